//! The body's hidden truth (SPEC §10): a description plus the deviations of the real robot from
//! it, given in a TOML file.
//!
//! ```toml
//! robot = "icub"                  # a built-in robot; or urdf = "arm.urdf", base = "..", tip = ".."
//! chain = "right_arm_torso"       # default: the robot's first chain
//! points = ["r_palm"]             # default: the chain's main point
//! markers_mm = 50.0               # a marker board: 3 more points, 50 mm along the first's axes
//! seed = 1                        # draws the random deviations below
//!
//! [deviations]
//! zero_offset_deg = [0.5, 0, ...] # per joint: the encoder reads q, the joint is at q + offset
//! zero_offset_sigma_deg = 0.5     # or drawn per rotating joint, N(0, σ²)
//! zero_offset_mm = [0, 0, 1.5]    # a sliding joint's offset (mm)
//! origin_mm = [[1, 0, -2], ...]   # per joint: its origin translated in its parent's frame
//! origin_sigma_mm = 2.0           # or drawn per joint and axis
//! origin_deg = [[0.1, 0, 0], ...] # per joint: its origin turned (roll, pitch, yaw)
//! origin_sigma_deg = 0.3          # or drawn per joint and axis
//!
//! [tool]                          # an unknown rigid tool or grasp: the point moves
//! offset_mm = [0, 0, 150]         #   by this, in the frame of the link carrying it
//!
//! [sag]                           # elastic droop, not rigid: the point sinks by
//! mm_per_m = 5.0                  #   this much per metre of horizontal reach from the base axis
//! ```
//!
//! Explicit values and drawn ones add. Everything is seeded.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::kinematics::{Chain, ChainWorkspace, JointKind, Model, builtin, urdf};

/// The deviations section of a real-body file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Deviations {
    /// Per chain joint, the encoder's zero offset (deg): the joint is at the reading plus this.
    #[serde(default)]
    pub zero_offset_deg: Vec<f64>,
    /// Standard deviation of a zero offset drawn per rotating joint, N(0, σ²) (deg).
    #[serde(default)]
    pub zero_offset_sigma_deg: f64,
    /// Per chain joint, a sliding (prismatic) joint's zero offset (mm); 0 for a rotating one.
    #[serde(default)]
    pub zero_offset_mm: Vec<f64>,
    /// Per chain joint, its origin translated in its parent's frame (mm).
    #[serde(default)]
    pub origin_mm: Vec<[f64; 3]>,
    /// Standard deviation of an origin translation drawn per joint and axis (mm).
    #[serde(default)]
    pub origin_sigma_mm: f64,
    /// Per chain joint, its origin turned by roll, pitch, yaw (deg).
    #[serde(default)]
    pub origin_deg: Vec<[f64; 3]>,
    /// Standard deviation of an origin rotation drawn per joint and axis (deg).
    #[serde(default)]
    pub origin_sigma_deg: f64,
}

/// An unknown rigid tool or grasp offset of the effector point.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolOffset {
    /// The effector point's shift in the frame of the link carrying it (mm).
    pub offset_mm: [f64; 3],
}

/// Elastic sag: the point sinks by `mm_per_m` per metre of horizontal distance from the base's
/// z axis.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sag {
    /// Sink of the point (mm) per metre of horizontal reach from the base's z axis.
    pub mm_per_m: f64,
}

/// A real-body file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealBodyFile {
    /// A built-in robot the body is described by; exclusive with `urdf`.
    #[serde(default)]
    pub robot: Option<String>,
    /// A URDF description, relative to the real-body file's folder; needs `base` and `tip`.
    #[serde(default)]
    pub urdf: Option<PathBuf>,
    /// With `urdf`: the chain's base link.
    #[serde(default)]
    pub base: Option<String>,
    /// With `urdf`: the chain's tip link.
    #[serde(default)]
    pub tip: Option<String>,
    /// The chain babbled (default: the robot's first chain).
    #[serde(default)]
    pub chain: Option<String>,
    /// The points observed (default: the chain's main point).
    #[serde(default)]
    pub points: Vec<String>,
    /// A marker board on the first point's link ([`RealBody::with_marker_board`]).
    #[serde(default)]
    pub markers_mm: Option<f64>,
    /// Seed of the drawn deviations (default 0).
    #[serde(default)]
    pub seed: u64,
    /// How the real joints differ from the description (none by default).
    #[serde(default)]
    pub deviations: Deviations,
    /// An unknown rigid tool or grasp moving the effector points.
    #[serde(default)]
    pub tool: Option<ToolOffset>,
    /// Elastic droop of the points.
    #[serde(default)]
    pub sag: Option<Sag>,
}

/// A body as it really is: its description's chain (what the robot believes), the true chain
/// (origins moved, tool attached), the encoders' zero offsets and the sag.
#[derive(Debug, Clone)]
pub struct RealBody {
    /// The description, with the chain's joints and points.
    pub nominal: Chain,
    /// The same chain on the true, deviated model.
    pub truth: Chain,
    /// Per chain joint (rad or m): the joint is at the reading plus this.
    pub zero_offset: Vec<f64>,
    /// Sink per metre of horizontal reach (m/m).
    pub sag: f64,
}

fn finite(file: &str, field: &str, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::Invalid(format!(
            "{file}: {field} = {} is not a finite number",
            crate::io::shown(v)
        )))
    }
}

/// The description's chain a real-body file names (a built-in robot or a URDF), with its
/// observed points, and the chain's name.
fn described_chain(f: &RealBodyFile, path: &Path, file: &str) -> Result<(Chain, String)> {
    let model: Arc<Model> = match (&f.robot, &f.urdf) {
        (Some(r), None) => builtin::load(r)?,
        (None, Some(u)) => {
            let u = path.parent().unwrap_or(Path::new(".")).join(u);
            let base = f
                .base
                .as_deref()
                .ok_or_else(|| Error::Invalid(format!("{file}: urdf needs base = \"LINK\"")))?;
            let tip = f
                .tip
                .as_deref()
                .ok_or_else(|| Error::Invalid(format!("{file}: urdf needs tip = \"LINK\"")))?;
            Arc::new(urdf::load_file(&u, base, &[tip])?)
        }
        _ => {
            return Err(Error::Invalid(format!(
                "{file}: give robot = \"NAME\" or urdf = \"FILE\" (one of them)"
            )));
        }
    };
    let chain_name = match &f.chain {
        Some(c) => c.clone(),
        None => model
            .chains
            .first()
            .map(|c| c.name.clone())
            .ok_or_else(|| Error::Invalid(format!("{file}: the robot defines no chain")))?,
    };
    let nominal = Chain::named(model.clone(), &chain_name)?;
    let points: Vec<String> = if f.points.is_empty() {
        nominal.point_names().take(1).map(String::from).collect()
    } else {
        f.points.clone()
    };
    let pts: Vec<&str> = points.iter().map(String::as_str).collect();
    Ok((nominal.with_points(&pts)?, chain_name))
}

/// Whether the deviations have one entry per joint of an `n`-joint chain (or none) and every
/// value is finite and in its range.
fn check_deviations(d: &Deviations, file: &str, n: usize, chain_name: &str) -> Result<()> {
    for (field, len) in [
        ("deviations.zero_offset_deg", d.zero_offset_deg.len()),
        ("deviations.zero_offset_mm", d.zero_offset_mm.len()),
        ("deviations.origin_mm", d.origin_mm.len()),
        ("deviations.origin_deg", d.origin_deg.len()),
    ] {
        if len != 0 && len != n {
            return Err(Error::Invalid(format!(
                "{file}: {field} has {len} entries, the chain '{chain_name}' has {n} joints"
            )));
        }
    }
    for (field, v) in [
        ("deviations.zero_offset_sigma_deg", d.zero_offset_sigma_deg),
        ("deviations.origin_sigma_mm", d.origin_sigma_mm),
        ("deviations.origin_sigma_deg", d.origin_sigma_deg),
    ] {
        if finite(file, field, v)? < 0.0 || v > 1e4 {
            return Err(Error::Invalid(format!(
                "{file}: {field} = {} is not in [0, 10000]",
                crate::io::shown(v)
            )));
        }
    }
    check_rows(file, "deviations.origin_mm", &d.origin_mm, 1e4)?;
    check_rows(file, "deviations.origin_deg", &d.origin_deg, 360.0)?;
    for (i, v) in d.zero_offset_deg.iter().enumerate() {
        if finite(file, "deviations.zero_offset_deg", *v)?.abs() > 360.0 {
            return Err(Error::Invalid(format!(
                "{file}: deviations.zero_offset_deg[{i}] = {v} is beyond ±360"
            )));
        }
    }
    for (i, v) in d.zero_offset_mm.iter().enumerate() {
        if finite(file, "deviations.zero_offset_mm", *v)?.abs() > 1e4 {
            return Err(Error::Invalid(format!(
                "{file}: deviations.zero_offset_mm[{i}] = {v} is beyond ±10000"
            )));
        }
    }
    Ok(())
}

/// Every value of rows of three finite and within ±`limit`.
fn check_rows(file: &str, field: &str, v: &[[f64; 3]], limit: f64) -> Result<()> {
    for (i, row) in v.iter().enumerate() {
        for x in row {
            if finite(file, field, *x)?.abs() > limit {
                return Err(Error::Invalid(format!(
                    "{file}: {field}[{i}] = {} is beyond ±{limit}",
                    crate::io::shown(*x)
                )));
            }
        }
    }
    Ok(())
}

/// An offset in the other joint kind's unit is a mistake, not something to convert.
fn check_offset_units(
    d: &Deviations,
    file: &str,
    nominal: &Chain,
    kinds: &[JointKind],
) -> Result<()> {
    for (i, kind) in kinds.iter().enumerate() {
        let name = &nominal.model().joints[nominal.joint_indices()[i]].name;
        let (field, v) = if kind.is_rotational() {
            ("zero_offset_mm", d.zero_offset_mm.get(i))
        } else {
            ("zero_offset_deg", d.zero_offset_deg.get(i))
        };
        if let Some(v) = v.filter(|v| **v != 0.0) {
            let (what, unit) = if kind.is_rotational() {
                ("turns", "zero_offset_deg")
            } else {
                ("slides", "zero_offset_mm")
            };
            return Err(Error::Invalid(format!(
                "{file}: deviations.{field}[{i}] = {v}, but joint '{name}' {what}: give its \
                 offset in deviations.{unit}"
            )));
        }
    }
    Ok(())
}

/// Each joint's encoder zero offset (rad or m) and origin deviation (mm, deg), the given
/// values plus the seeded draws.
#[allow(clippy::type_complexity)]
fn draw_deviations(
    d: &Deviations,
    seed: u64,
    kinds: &[JointKind],
) -> (Vec<f64>, Vec<([f64; 3], [f64; 3])>) {
    let n = kinds.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut gauss = |s: f64| rng.sample::<f64, _>(StandardNormal) * s;
    let mut zero_offset = vec![0.0; n];
    let mut origin = vec![([0.0; 3], [0.0; 3]); n];
    for j in 0..n {
        // The draw is made for every joint so a chain's offsets do not depend on its kinds.
        let drawn = gauss(d.zero_offset_sigma_deg);
        zero_offset[j] = if kinds[j].is_rotational() {
            (d.zero_offset_deg.get(j).copied().unwrap_or(0.0) + drawn).to_radians()
        } else {
            d.zero_offset_mm.get(j).copied().unwrap_or(0.0) * 1e-3
        };
        for k in 0..3 {
            origin[j].0[k] = d.origin_mm.get(j).map_or(0.0, |v| v[k]) + gauss(d.origin_sigma_mm);
            origin[j].1[k] = d.origin_deg.get(j).map_or(0.0, |v| v[k]) + gauss(d.origin_sigma_deg);
        }
    }
    (zero_offset, origin)
}

impl RealBody {
    /// Read and parse a real-body file (TOML, as in the module's example).
    pub fn load(path: &Path) -> Result<RealBody> {
        let text = crate::io::read_text(path, crate::io::SETTINGS_LIMIT, "real-body file")?;
        RealBody::parse(&text, path)
    }

    /// Parse a real-body file; a URDF it names is relative to `path`'s folder.
    pub fn parse(text: &str, path: &Path) -> Result<RealBody> {
        let file = path.display().to_string();
        let f: RealBodyFile =
            toml::from_str(text).map_err(|e| Error::Invalid(format!("{file}: {e}")))?;
        let (nominal, chain_name) = described_chain(&f, path, &file)?;
        let n = nominal.dof();
        let d = &f.deviations;
        check_deviations(d, &file, n, &chain_name)?;
        let kinds: Vec<JointKind> = nominal
            .joint_indices()
            .iter()
            .map(|&j| nominal.model().joints[j].kind)
            .collect();
        check_offset_units(d, &file, &nominal, &kinds)?;
        if let Some(t) = &f.tool {
            check_rows(&file, "tool.offset_mm", &[t.offset_mm], 1e4)?;
        }
        let sag = match &f.sag {
            Some(s) => {
                let v = finite(&file, "sag.mm_per_m", s.mm_per_m)?;
                if v.abs() > 1e3 {
                    return Err(Error::Invalid(format!(
                        "{file}: sag.mm_per_m = {v} is beyond ±1000"
                    )));
                }
                v * 1e-3
            }
            None => 0.0,
        };
        let (zero_offset, origin) = draw_deviations(d, f.seed, &kinds);
        let mut body = RealBody {
            truth: nominal.clone(),
            nominal,
            zero_offset,
            sag,
        };
        let mut m = (**body.nominal.model()).clone();
        for (c, &j) in body.nominal.joint_indices().iter().enumerate() {
            let (t, r) = origin[c];
            m.joints[j].origin *= deviation(t, r);
        }
        body.truth = rebuild(&body.nominal, m)?;
        if let Some(t) = &f.tool {
            body.grasp(t.offset_mm)?;
        }
        match f.markers_mm {
            Some(mm) => body
                .with_marker_board(finite(&file, "markers_mm", mm)?)
                .map_err(|e| Error::Invalid(format!("{file}: markers_mm: {e}"))),
            None => Ok(body),
        }
    }

    /// This body with a marker board on its first point's link: three more points observed,
    /// `lever_mm` along the first point's axes (`<point>+x`, `+y`, `+z`), on the description
    /// and on the truth alike (a tool grasped carries them with the point). More coordinates a
    /// look: the fit's noise floor falls as the square root of the points seen.
    pub fn with_marker_board(&self, lever_mm: f64) -> Result<RealBody> {
        let first = self
            .nominal
            .point_names()
            .next()
            .ok_or_else(|| Error::Invalid("the chain observes no point".into()))?
            .to_string();
        let mut points: Vec<String> = self.nominal.point_names().map(String::from).collect();
        points.extend(crate::kinematics::marker_names(&first));
        let pts: Vec<&str> = points.iter().map(String::as_str).collect();
        let on = |c: &Chain| -> Result<Chain> {
            let m = c.model().with_markers(&first, lever_mm * 1e-3)?;
            rebuild(c, m)?.with_points(&pts)
        };
        Ok(RealBody {
            nominal: on(&self.nominal)?,
            truth: on(&self.truth)?,
            zero_offset: self.zero_offset.clone(),
            sag: self.sag,
        })
    }

    /// The description itself as a real body (no deviation).
    pub fn nominal(chain: &Chain) -> RealBody {
        RealBody {
            nominal: chain.clone(),
            truth: chain.clone(),
            zero_offset: vec![0.0; chain.dof()],
            sag: 0.0,
        }
    }

    /// A rigid tool grasped: every effector point moves by `offset_mm` in its link's frame.
    pub fn grasp(&mut self, offset_mm: [f64; 3]) -> Result<()> {
        let mut m = (**self.truth.model()).clone();
        let names: Vec<String> = self.truth.point_names().map(String::from).collect();
        for p in &names {
            let f = m.frame_index(p)?;
            m.frames[f].offset *= deviation(offset_mm, [0.0; 3]);
        }
        self.truth = rebuild(&self.truth, m)?;
        Ok(())
    }

    /// A link bent at its root: the link leading to chain joint `joint` (and all beyond it)
    /// turns by `deg` about `axis` of the frame it hangs from.
    pub fn bend(&mut self, joint: usize, axis: [f64; 3], deg: f64) -> Result<()> {
        let j = *self.truth.joint_indices().get(joint).ok_or_else(|| {
            Error::Invalid(format!(
                "bend: joint {joint} of a {}-joint chain",
                self.truth.dof()
            ))
        })?;
        let axis = Vector3::from(axis);
        if !(axis.iter().all(|v| v.is_finite()) && axis.norm() > 1e-9 && deg.is_finite()) {
            return Err(Error::Invalid(format!(
                "bend: axis {:?} and angle {deg}° must be finite, the axis not zero",
                axis.as_slice()
            )));
        }
        let mut m = (**self.truth.model()).clone();
        let r =
            UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), deg.to_radians());
        m.joints[j].origin =
            Isometry3::from_parts(Translation3::identity(), r) * m.joints[j].origin;
        self.truth = rebuild(&self.truth, m)?;
        Ok(())
    }

    /// An encoder slipped: chain joint `joint` now sits `deg` away from what it reads.
    pub fn slip(&mut self, joint: usize, deg: f64) -> Result<()> {
        let dof = self.truth.dof();
        let j =
            *self.truth.joint_indices().get(joint).ok_or_else(|| {
                Error::Invalid(format!("slip: joint {joint} of a {dof}-joint chain"))
            })?;
        let kind = self.truth.model().joints[j].kind;
        if !kind.is_rotational() || !deg.is_finite() {
            return Err(Error::Invalid(format!(
                "slip: {deg}° on joint '{}', which must turn and the angle be finite",
                self.truth.model().joints[j].name
            )));
        }
        self.zero_offset[joint] += deg.to_radians();
        Ok(())
    }

    /// The whole robot as it really is: the truth's model with each chain joint's zero offset
    /// folded into its origin (a joint read at q sits at q + offset), so every exact chain of
    /// it (the other arm, a twin, the hand's frame) is the real body. A sag bends no joint and
    /// has no such model: refused.
    pub fn true_model(&self) -> Result<Arc<Model>> {
        if self.sag != 0.0 {
            return Err(Error::Invalid(
                "the real body sags, which no rigid description holds; its true model exists \
                 only without [sag]"
                    .into(),
            ));
        }
        let mut m = (**self.truth.model()).clone();
        for (c, &j) in self.truth.joint_indices().iter().enumerate() {
            let o = self.zero_offset[c];
            if o == 0.0 {
                continue;
            }
            let joint = &mut m.joints[j];
            let shift = match joint.kind {
                JointKind::Prismatic => Isometry3::from_parts(
                    Translation3::from(joint.axis.into_inner() * o),
                    UnitQuaternion::identity(),
                ),
                JointKind::Revolute | JointKind::Continuous => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&joint.axis, o),
                ),
            };
            joint.origin *= shift;
        }
        Ok(Arc::new(m))
    }

    /// Scratch state for [`RealBody::positions`].
    pub fn workspace(&self) -> RealWorkspace {
        RealWorkspace {
            chain: self.truth.workspace(),
            q: vec![0.0; self.truth.dof()],
        }
    }

    /// Where the points truly are (m, base frame) when the encoders read `q`.
    pub fn positions(&self, ws: &mut RealWorkspace, q: &[f64], x: &mut [f64]) -> Result<()> {
        self.truth.check_joints(q)?;
        for ((t, v), o) in ws.q.iter_mut().zip(q).zip(&self.zero_offset) {
            *t = v + o;
        }
        self.truth.positions(&mut ws.chain, &ws.q, x)?;
        if self.sag != 0.0 {
            for p in x.chunks_exact_mut(3) {
                p[2] -= self.sag * (p[0] * p[0] + p[1] * p[1]).sqrt();
            }
        }
        Ok(())
    }

    /// Where the chain's joints truly are (their frames' origins, on their axes; m, base frame)
    /// when the encoders read `q`, three values per joint, sagging as the points do.
    pub fn joint_positions(&self, ws: &mut RealWorkspace, q: &[f64], x: &mut [f64]) -> Result<()> {
        let mut points = vec![0.0; self.truth.n_outputs()];
        self.positions(ws, q, &mut points)?;
        self.last_joint_positions(ws, x)
    }

    /// [`RealBody::joint_positions`] at the posture of the last [`RealBody::positions`] on
    /// `ws`, without computing it again.
    pub fn last_joint_positions(&self, ws: &RealWorkspace, x: &mut [f64]) -> Result<()> {
        let n = self.truth.dof();
        if x.len() != 3 * n {
            return Err(Error::Invalid(format!(
                "joint positions: {} values for {n} joints",
                x.len()
            )));
        }
        let poses = ws.chain.joint_poses();
        for (out, &j) in x.chunks_exact_mut(3).zip(self.truth.joint_indices()) {
            let t = poses[j].translation.vector;
            out.copy_from_slice(&[t.x, t.y, t.z - self.sag * t.x.hypot(t.y)]);
        }
        Ok(())
    }
}

/// Scratch state of a real body's evaluation.
#[derive(Debug, Clone)]
pub struct RealWorkspace {
    chain: ChainWorkspace,
    q: Vec<f64>,
}

/// A rigid deviation: a translation (mm) after a roll–pitch–yaw rotation (deg).
fn deviation(t_mm: [f64; 3], rpy_deg: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(t_mm[0] * 1e-3, t_mm[1] * 1e-3, t_mm[2] * 1e-3),
        UnitQuaternion::from_euler_angles(
            rpy_deg[0].to_radians(),
            rpy_deg[1].to_radians(),
            rpy_deg[2].to_radians(),
        ),
    )
}

/// The chain `like` on another model of the same joints and frames.
fn rebuild(like: &Chain, model: Model) -> Result<Chain> {
    let joints: Vec<&str> = like.joint_names().collect();
    let points: Vec<&str> = like.point_names().collect();
    Chain::new(Arc::new(model), like.name(), &joints, &points)
}
