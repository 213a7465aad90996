//! The robot description format (`robots/*.toml`): serial Denavit–Hartenberg segments joined
//! into a tree, named frames, chains and variants. The format is documented in `robots/README.md`.
//!
//! A DH row is `Rz(q + offset) · Tz(d) · Tx(a) · Rx(alpha)` (standard DH, as iKin builds it).
//! Since `Rz(q + offset) = Rz(q) · Rz(offset)`, a row is a joint rotating about the incoming z axis
//! followed by a fixed transform; a row without a joint is only the fixed transform. That split lets
//! one shared joint (iCub's torso yaw) feed branches whose fixed parts differ.

use std::collections::{BTreeMap, HashMap};

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use super::arms::{Arm, TwoArms};
use super::model::{ChainSpec, Frame, Joint, JointKind, Limits, Model};
use crate::error::{Error, Result};

/// The `format` value every robot file must carry.
pub const FORMAT: &str = "bodyschema-robot/1";

/// A robot description file as written (`robots/*.toml`), before [`RobotFile::build`] makes
/// it a [`Model`].
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotFile {
    /// Format tag; must be [`FORMAT`].
    pub format: String,
    /// The robot's name; each variant loads as `name-variant`.
    pub name: String,
    /// What the robot is, in words.
    pub description: String,
    /// Where the root frame is and which way its axes point, in words.
    pub root_frame: String,
    /// Short source tags used in the `source` fields, with what they point to.
    #[serde(default)]
    pub sources: BTreeMap<String, String>,
    /// Name of the configuration the plain robot name loads (for the listing only).
    #[serde(default)]
    pub default_variant: Option<String>,
    /// The root frame to the first DH frame; the identity when absent.
    #[serde(default)]
    pub base: Option<BaseSpec>,
    /// Serial runs of DH rows (`[[segment]]`), each hanging from the root or an earlier frame.
    #[serde(rename = "segment")]
    pub segments: Vec<SegmentSpec>,
    /// Points rigidly offset from frames (`[[point]]`), such as tool centre points.
    #[serde(rename = "point", default)]
    pub points: Vec<PointSpec>,
    /// The chains the file defines (`[[chain]]`).
    #[serde(rename = "chain")]
    pub chains: Vec<ChainFileSpec>,
    /// Variants of the robot (`[[variant]]`): named overrides of row values.
    #[serde(rename = "variant", default)]
    pub variants: Vec<VariantSpec>,
    /// Where reaches start unless told otherwise (`[start]`); joints it does not name start at
    /// the middle of their limits.
    #[serde(default)]
    pub start: Option<StartSpec>,
    /// Two arms over a shared torso (`[arms]`), for the arms preset and the mirror rule.
    #[serde(default)]
    pub arms: Option<ArmsSpec>,
}

/// Two arms over a shared torso (`[arms]`), each named by a chain of the file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmsSpec {
    /// The chain of the torso's joints, shared by both arms.
    pub torso: String,
    /// The chain of the right arm's own joints; its first point is the hand.
    pub right: String,
    /// The chain of the left arm's own joints, joint for joint and point for point the right's
    /// mirror image.
    pub left: String,
    /// The mirror rule, when the arms are mirror images: the joints whose sign flips between a
    /// posture and its mirror image (y mirrored).
    #[serde(default)]
    pub mirror_negates: Option<Vec<String>>,
    /// Where the arrangement and the rule come from (a tag of `sources`).
    pub source: String,
}

/// A start posture (`[start]`): joint angles by name, with their source.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartSpec {
    /// Angle of each named joint (deg), inside its limits.
    pub deg: BTreeMap<String, f64>,
    /// Where the posture comes from (a tag of `sources`).
    pub source: String,
}

/// Root frame ← first DH frame (iKin's H0).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseSpec {
    /// Rotation matrix, by rows.
    pub rotation: [[f64; 3]; 3],
    /// Translation (m).
    pub translation: [f64; 3],
    /// Where the values come from (a tag of `sources`, and the place in it).
    pub source: String,
}

/// A serial run of DH rows (`[[segment]]`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentSpec {
    /// The segment's name; a chain may list it to stand for all its joints.
    pub name: String,
    /// `"root"` or the name of a frame declared earlier (a segment hangs from it).
    pub parent: String,
    /// The DH rows, in order from the parent frame.
    pub rows: Vec<RowSpec>,
}

/// One DH row. Lengths in m, angles in degrees.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RowSpec {
    /// Joint name; absent for a fixed row.
    #[serde(default)]
    pub joint: Option<String>,
    /// Name of a fixed row (so a variant can override it).
    #[serde(default)]
    pub name: Option<String>,
    /// DH link length a, along the new x axis (m).
    pub a: f64,
    /// DH link offset d, along the incoming z axis (m).
    pub d: f64,
    /// DH link twist alpha, about the new x axis (deg).
    pub alpha_deg: f64,
    /// Angle added to the joint's q about the incoming z axis (deg).
    pub offset_deg: f64,
    /// Lower position limit (deg); give both limits, or neither for a continuous joint.
    #[serde(default)]
    pub min_deg: Option<f64>,
    /// Upper position limit (deg).
    #[serde(default)]
    pub max_deg: Option<f64>,
    /// Velocity limit (deg/s) where the source gives one.
    #[serde(default)]
    pub vmax_deg_s: Option<f64>,
    /// Position held when the joint is not driven (deg); 0 if absent.
    #[serde(default)]
    pub home_deg: Option<f64>,
    /// Name of a frame placed at the end of this row.
    #[serde(default)]
    pub frame: Option<String>,
    /// Where the row's values come from (tags of `sources`); must not be empty.
    pub source: String,
}

impl RowSpec {
    fn label(&self) -> Option<&str> {
        self.joint.as_deref().or(self.name.as_deref())
    }
}

/// A point rigidly offset from a frame (a tool centre point).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointSpec {
    /// The point's name, unique among frames and points.
    pub name: String,
    /// The frame it is fixed to.
    pub parent: String,
    /// Offset in the parent frame (m).
    pub translation: [f64; 3],
    /// Where the offset comes from (a tag of `sources`, and the place in it).
    pub source: String,
}

/// A chain as the file declares it (`[[chain]]`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChainFileSpec {
    /// The chain's name.
    pub name: String,
    /// What the chain is, in words.
    pub description: String,
    /// Joint names or segment names (a segment stands for all its joints, in order).
    pub joints: Vec<String>,
    /// Effector points (frames or points); the first is the main effector.
    pub points: Vec<String>,
}

/// A variant of the robot (`[[variant]]`): the file's body with some row values overridden.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantSpec {
    /// The variant's name; the robot loads as `name-variant` with it.
    pub name: String,
    /// What differs from the plain robot, in words.
    pub description: String,
    /// The row values it changes.
    #[serde(rename = "override")]
    pub overrides: Vec<OverrideSpec>,
}

/// One overridden row value of a variant.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OverrideSpec {
    /// Joint name or fixed-row name.
    pub row: String,
    /// `a`, `d`, `alpha_deg` or `offset_deg`.
    pub field: String,
    /// The new value (m for `a` and `d`, deg for the angles).
    pub value: f64,
    /// Where the new value comes from (a tag of `sources`, and the place in it).
    pub source: String,
}

impl RobotFile {
    /// Parses a robot file's TOML text and checks its format tag; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<RobotFile> {
        let rf: RobotFile = toml::from_str(text).map_err(|e| Error::RobotFile {
            file: file.to_string(),
            message: e.to_string(),
        })?;
        if rf.format != FORMAT {
            return Err(Error::RobotFile {
                file: file.to_string(),
                message: format!("format '{}' is not '{FORMAT}'", rf.format),
            });
        }
        Ok(rf)
    }

    /// Names this file answers to: its own name, and `name-variant` for each variant.
    pub fn configurations(&self) -> Vec<String> {
        std::iter::once(self.name.clone())
            .chain(
                self.variants
                    .iter()
                    .map(|v| format!("{}-{}", self.name, v.name)),
            )
            .collect()
    }

    /// Build the model; `variant` selects one of the file's variants.
    pub fn build(&self, variant: Option<&str>, file: &str) -> Result<Model> {
        let ck = Checker {
            file,
            sources: &self.sources,
        };
        self.check_header(&ck)?;
        let (segments, name, description) = self.apply_variant(variant, &ck)?;
        let base = self.base_transform(&ck)?;
        let mut tree = Tree::default();
        for (seg, rows) in self.segments.iter().zip(&segments) {
            tree.add_segment(seg, rows, base, &ck)?;
        }
        for p in &self.points {
            tree.add_point(p, &ck)?;
        }
        let chains = self.chain_specs(&tree.segment_joints);
        if let Some(st) = &self.start {
            apply_start(st, &mut tree.joints, &ck)?;
        }
        let arms = match &self.arms {
            None => None,
            Some(a) => Some(two_arms(a, &chains, &ck)?),
        };
        let model = Model {
            name,
            description,
            root_frame: self.root_frame.clone(),
            joints: tree.joints,
            frames: tree.frames,
            chains,
            arms,
        };
        model.validate().map_err(|e| ck.err(e.to_string()))?;
        Ok(model)
    }

    /// The checks that need no row: the default variant is not a variant, and the base, the
    /// points and the overrides are traced to sources.
    fn check_header(&self, ck: &Checker) -> Result<()> {
        if let Some(d) = &self.default_variant
            && self.variants.iter().any(|v| &v.name == d)
        {
            return Err(ck.err(format!(
                "default_variant '{d}' is one of the variants, but the plain name '{}' loads \
                 the file's own rows, not a variant",
                self.name
            )));
        }
        if let Some(b) = &self.base {
            ck.source("base", &b.source)?;
        }
        for p in &self.points {
            ck.source(&format!("point '{}'", p.name), &p.source)?;
        }
        for v in &self.variants {
            for o in &v.overrides {
                ck.source(&format!("variant '{}' row '{}'", v.name, o.row), &o.source)?;
            }
        }
        Ok(())
    }

    /// The segments' rows with `variant`'s overrides applied, and the model's name and
    /// description for it.
    fn apply_variant(
        &self,
        variant: Option<&str>,
        ck: &Checker,
    ) -> Result<(Vec<Vec<RowSpec>>, String, String)> {
        let mut segments: Vec<Vec<RowSpec>> =
            self.segments.iter().map(|s| s.rows.clone()).collect();
        let Some(v) = variant else {
            return Ok((segments, self.name.clone(), self.description.clone()));
        };
        let spec = self.variants.iter().find(|s| s.name == v).ok_or_else(|| {
            ck.err(format!(
                "no variant '{v}'; variants: {}",
                self.variants
                    .iter()
                    .map(|s| s.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })?;
        for o in &spec.overrides {
            let row = segments
                .iter_mut()
                .flatten()
                .find(|r| r.label() == Some(o.row.as_str()))
                .ok_or_else(|| {
                    ck.err(format!("variant '{v}' overrides unknown row '{}'", o.row))
                })?;
            match o.field.as_str() {
                "a" => row.a = o.value,
                "d" => row.d = o.value,
                "alpha_deg" => row.alpha_deg = o.value,
                "offset_deg" => row.offset_deg = o.value,
                f => {
                    return Err(ck.err(format!(
                        "variant '{v}' row '{}': field '{f}' cannot be overridden (a, d, alpha_deg, offset_deg)",
                        o.row
                    )));
                }
            }
        }
        let name = format!("{}-{}", self.name, v);
        let description = format!("{} Variant {v}: {}", self.description, spec.description);
        Ok((segments, name, description))
    }

    /// Root frame ← first DH frame: `[base]`, checked to be a rotation, or the identity.
    fn base_transform(&self, ck: &Checker) -> Result<Isometry3<f64>> {
        let Some(b) = &self.base else {
            return Ok(Isometry3::identity());
        };
        ck.finite(b.rotation.iter().flatten().chain(&b.translation), "base")?;
        let m = Matrix3::from_row_slice(&b.rotation.concat());
        if (m.transpose() * m - Matrix3::identity()).abs().max() > 1e-9
            || (m.determinant() - 1.0).abs() > 1e-9
        {
            return Err(ck.err("base.rotation is not a rotation matrix".into()));
        }
        let r = Rotation3::from_matrix_unchecked(m);
        Ok(Isometry3::from_parts(
            Translation3::from(Vector3::from(b.translation)),
            UnitQuaternion::from_rotation_matrix(&r),
        ))
    }

    /// The file's chains, each segment name standing for the segment's joints.
    fn chain_specs(&self, segment_joints: &HashMap<String, Vec<String>>) -> Vec<ChainSpec> {
        self.chains
            .iter()
            .map(|c| ChainSpec {
                name: c.name.clone(),
                description: c.description.clone(),
                joints: c
                    .joints
                    .iter()
                    .flat_map(|j| {
                        segment_joints
                            .get(j.as_str())
                            .cloned()
                            .unwrap_or_else(|| vec![j.clone()])
                    })
                    .collect(),
                points: c.points.clone(),
            })
            .collect()
    }
}

/// The file being built, for its errors and its source tags.
struct Checker<'a> {
    file: &'a str,
    sources: &'a BTreeMap<String, String>,
}

impl Checker<'_> {
    fn err(&self, message: String) -> Error {
        Error::RobotFile {
            file: self.file.to_string(),
            message,
        }
    }

    /// Every value is traced: a source begins with a tag the file's [sources] explains.
    fn source(&self, at: &str, source: &str) -> Result<()> {
        let tag = source
            .trim_start()
            .split(|c: char| c.is_whitespace() || ",;:(".contains(c))
            .next()
            .unwrap_or("");
        if self.sources.contains_key(tag) {
            return Ok(());
        }
        let tags: Vec<&str> = self.sources.keys().map(String::as_str).collect();
        Err(self.err(if source.trim().is_empty() {
            format!("{at}: source is empty")
        } else {
            format!(
                "{at}: source '{source}' does not begin with a tag of [sources] (tags: {})",
                if tags.is_empty() {
                    "none: the file has no [sources] table".to_string()
                } else {
                    tags.join(", ")
                }
            )
        }))
    }

    fn finite<'v>(&self, values: impl IntoIterator<Item = &'v f64>, at: &str) -> Result<()> {
        match values.into_iter().find(|v| !v.is_finite()) {
            Some(v) => Err(self.err(format!("{at}: value {v} is not finite"))),
            None => Ok(()),
        }
    }
}

/// The joint tree as the segments and points build it.
#[derive(Default)]
struct Tree {
    joints: Vec<Joint>,
    frames: Vec<Frame>,
    /// Frame name -> (carrying joint, offset).
    anchors: HashMap<String, (Option<usize>, Isometry3<f64>)>,
    segment_joints: HashMap<String, Vec<String>>,
}

impl Tree {
    /// Hangs a segment's rows from its parent frame (the root's is `base`).
    fn add_segment(
        &mut self,
        seg: &SegmentSpec,
        rows: &[RowSpec],
        base: Isometry3<f64>,
        ck: &Checker,
    ) -> Result<()> {
        let (mut last, mut pending) = if seg.parent == "root" {
            (None, base)
        } else {
            *self.anchors.get(&seg.parent).ok_or_else(|| {
                ck.err(format!(
                    "segment '{}': parent frame '{}' is not declared before it",
                    seg.name, seg.parent
                ))
            })?
        };
        let mut names = Vec::new();
        for (k, row) in rows.iter().enumerate() {
            let at = format!(
                "segment '{}' row {} ({})",
                seg.name,
                k + 1,
                row.label().unwrap_or("fixed")
            );
            ck.finite(
                [row.a, row.d, row.alpha_deg, row.offset_deg]
                    .iter()
                    .chain(&row.min_deg)
                    .chain(&row.max_deg)
                    .chain(&row.vmax_deg_s)
                    .chain(&row.home_deg),
                &at,
            )?;
            ck.source(&at, &row.source)?;
            let fixed = Isometry3::rotation(Vector3::z() * row.offset_deg.to_radians())
                * Isometry3::translation(row.a, 0.0, row.d)
                * Isometry3::rotation(Vector3::x() * row.alpha_deg.to_radians());
            if let Some(jn) = &row.joint {
                let (kind, limits) = joint_limits(row, &at, ck)?;
                self.joints.push(Joint {
                    name: jn.clone(),
                    parent: last,
                    origin: pending,
                    kind,
                    axis: Vector3::z_axis(),
                    limits,
                    velocity_limit: row.vmax_deg_s.map(f64::to_radians),
                    home: row.home_deg.unwrap_or(0.0).to_radians(),
                    start: None,
                });
                last = Some(self.joints.len() - 1);
                pending = fixed;
                names.push(jn.clone());
            } else {
                if row.min_deg.is_some() || row.max_deg.is_some() || row.vmax_deg_s.is_some() {
                    return Err(ck.err(format!("{at}: a fixed row has no limits")));
                }
                if row.home_deg.is_some() {
                    return Err(ck.err(format!("{at}: a fixed row has no home_deg (no joint)")));
                }
                pending *= fixed;
            }
            if let Some(f) = &row.frame {
                if self.anchors.insert(f.clone(), (last, pending)).is_some() {
                    return Err(ck.err(format!("{at}: frame '{f}' is declared twice")));
                }
                self.frames.push(Frame {
                    name: f.clone(),
                    parent: last,
                    offset: pending,
                });
            }
        }
        self.segment_joints.insert(seg.name.clone(), names);
        Ok(())
    }

    /// Fixes a point to its parent frame.
    fn add_point(&mut self, p: &PointSpec, ck: &Checker) -> Result<()> {
        ck.finite(p.translation.iter(), &format!("point '{}'", p.name))?;
        let (parent, offset) = *self.anchors.get(&p.parent).ok_or_else(|| {
            ck.err(format!(
                "point '{}': parent frame '{}' is not declared",
                p.name, p.parent
            ))
        })?;
        let offset =
            offset * Isometry3::translation(p.translation[0], p.translation[1], p.translation[2]);
        if self
            .anchors
            .insert(p.name.clone(), (parent, offset))
            .is_some()
        {
            return Err(ck.err(format!("point '{}' is declared twice", p.name)));
        }
        self.frames.push(Frame {
            name: p.name.clone(),
            parent,
            offset,
        });
        Ok(())
    }
}

/// A joint row's kind and limits: both limits make it revolute, neither continuous.
fn joint_limits(row: &RowSpec, at: &str, ck: &Checker) -> Result<(JointKind, Option<Limits>)> {
    match (row.min_deg, row.max_deg) {
        (Some(lo), Some(hi)) => {
            if lo > hi {
                return Err(ck.err(format!("{at}: min_deg {lo} > max_deg {hi}")));
            }
            Ok((
                JointKind::Revolute,
                Some(Limits {
                    min: lo.to_radians(),
                    max: hi.to_radians(),
                }),
            ))
        }
        (None, None) => Ok((JointKind::Continuous, None)),
        _ => Err(ck.err(format!("{at}: give both min_deg and max_deg"))),
    }
}

/// Sets the `[start]` posture on the joints it names, each inside its limits.
fn apply_start(st: &StartSpec, joints: &mut [Joint], ck: &Checker) -> Result<()> {
    ck.source("[start]", &st.source)?;
    for (name, &deg) in &st.deg {
        let at = format!("[start] deg.{name}");
        let j = joints
            .iter_mut()
            .find(|j| &j.name == name)
            .ok_or_else(|| ck.err(format!("{at}: the robot has no joint '{name}'")))?;
        ck.finite([deg].iter(), &at)?;
        let q = deg.to_radians();
        if let Some(l) = j.limits
            && !l.contains(q)
        {
            return Err(ck.err(format!(
                "{at} = {deg}: outside the joint's limits [{}, {}] deg",
                l.min.to_degrees(),
                l.max.to_degrees()
            )));
        }
        j.start = Some(q);
    }
    Ok(())
}

/// The two arms of `[arms]`, each from a chain of the file.
fn two_arms(a: &ArmsSpec, chains: &[ChainSpec], ck: &Checker) -> Result<TwoArms> {
    ck.source("[arms]", &a.source)?;
    let chain = |field: &str, name: &str| {
        chains.iter().find(|c| c.name == name).ok_or_else(|| {
            ck.err(format!(
                "[arms] {field} = '{name}': the file has no such chain"
            ))
        })
    };
    let arm = |field: &str, name: &str| -> Result<Arm> {
        let c = chain(field, name)?;
        Ok(Arm {
            chain: c.name.clone(),
            joints: c.joints.clone(),
            points: c.points.clone(),
        })
    };
    let two = TwoArms {
        torso: chain("torso", &a.torso)?.joints.clone(),
        right: arm("right", &a.right)?,
        left: arm("left", &a.left)?,
        mirror_negates: a.mirror_negates.clone(),
    };
    two.validate().map_err(|e| ck.err(e.to_string()))?;
    Ok(two)
}
