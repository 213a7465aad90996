//! The front door: a robot's body as it knows itself (its description, or a learnt schema),
//! beside the exact description that judges it, with what a reach needs (start posture,
//! imagined restarts, relaxation settings) in one place.
//!
//! Units here are SI throughout: metres and radians in and out (the PMP core works in mm).
//!
//! ```
//! use bodyschema::body::Body;
//!
//! // The iCub's right arm and torso, driven by its shipped kinematic-chain schema.
//! let body = Body::builtin("icub").chain("right_arm_torso").shipped().build()?;
//! let r = body.reach([-0.30, 0.10, 0.05])?;
//! assert!(r.reached());
//! // Where the true hand ends, from the description.
//! let miss = r.true_miss_m([-0.30, 0.10, 0.05]);
//! assert!(miss < 1e-3, "{miss} m");
//! # Ok::<(), bodyschema::Error>(())
//! ```

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::DMatrix;

use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model, builtin, urdf};
use crate::pmp::batch::{BatchParams, Goal, reach_all};
use crate::pmp::network::NetworkWorkspace;
use crate::pmp::pose::{self, Orientation};
use crate::pmp::preset::{self, Knowledge, Twin};
use crate::pmp::{
    Attractor, Fields, JointField, RelaxParams, Relaxation, Stiffness, Trajectory, Verdict,
};
use crate::schema::{Schema, shipped};

/// Where the robot's description comes from.
#[derive(Debug, Clone)]
enum Source {
    Builtin(String),
    Urdf {
        path: PathBuf,
        base: String,
        tip: String,
    },
}

/// How the body knows itself.
#[derive(Debug, Clone)]
enum Knows {
    Exact,
    Shipped,
    File(PathBuf),
    Schema(Box<Schema>),
}

/// Builds a [`Body`]: the robot, its chain and points, and how it knows itself.
#[derive(Debug, Clone)]
pub struct BodyBuilder {
    source: Source,
    chain: Option<String>,
    points: Vec<String>,
    knows: Knows,
    restarts: usize,
    seed: u64,
    /// Markers for pose goals on the first point, this far along its axes (m).
    markers: Option<f64>,
}

impl BodyBuilder {
    /// The chain to drive (default: the robot's first).
    pub fn chain(mut self, name: &str) -> Self {
        self.chain = Some(name.to_string());
        self
    }
    /// The points it reaches with (default: a schema's points, else the chain's first).
    pub fn points(mut self, names: &[&str]) -> Self {
        self.points = names.iter().map(|s| s.to_string()).collect();
        self
    }
    /// Know the body by its description (exact kinematics; the default).
    pub fn exact(mut self) -> Self {
        self.knows = Knows::Exact;
        self
    }
    /// Know it by the schema shipped for this robot ([`shipped::default_for`]).
    pub fn shipped(mut self) -> Self {
        self.knows = Knows::Shipped;
        self
    }
    /// Know it by a schema file (either kind).
    pub fn schema_file(mut self, path: impl AsRef<Path>) -> Self {
        self.knows = Knows::File(path.as_ref().to_path_buf());
        self
    }
    /// Know it by a schema already loaded or learnt.
    pub fn schema(mut self, schema: Schema) -> Self {
        self.knows = Knows::Schema(Box::new(schema));
        self
    }
    /// Imagined restarts tried while a goal is not reached (default 10).
    pub fn restarts(mut self, n: usize) -> Self {
        self.restarts = n;
        self
    }
    /// Seed of the restart postures (default 1).
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Pose goals ([`Body::reach_pose`]) on the first point: markers `lever_m` along its frame's
    /// axes become points of the body (`<point>+x`, `+y`, `+z`). The description gets them; a
    /// schema must have learnt them among its points. 0.1 m weighs 1 mm of position like 0.57°.
    /// Such a body relaxes with 100 equilibrium substeps and reaches when every pulled point is
    /// within 0.5 mm ([`Body::set_relax_params`] changes both).
    pub fn pose_goals(mut self, lever_m: f64) -> Self {
        self.markers = Some(lever_m);
        self
    }

    /// Loads the description and the schema, checks that they fit, and builds the body: its
    /// PMP networks, start posture and imagined restart postures.
    pub fn build(self) -> Result<Body> {
        const MAX_RESTARTS: usize = 10_000;
        if self.restarts > MAX_RESTARTS {
            return Err(Error::Invalid(format!(
                "{} restarts: at most {MAX_RESTARTS}",
                self.restarts
            )));
        }
        let mut model: Arc<Model> = match &self.source {
            Source::Builtin(name) => builtin::load(name)?,
            Source::Urdf { path, base, tip } => Arc::new(urdf::load_file(path, base, &[tip])?),
        };
        let chain_name = match &self.chain {
            Some(c) => c.clone(),
            None => model
                .chains
                .first()
                .map(|c| c.name.clone())
                .ok_or_else(|| Error::Invalid(format!("robot '{}' has no chain", model.name)))?,
        };
        let mut points_wanted = self.points.clone();
        if let Some(lever) = self.markers {
            let hand = match points_wanted.first() {
                Some(p) => p.clone(),
                None => match &self.knows {
                    Knows::Schema(s) => s.points()[0].clone(),
                    _ => model.chain_spec(&chain_name)?.points[0].clone(),
                },
            };
            model = Arc::new(model.with_markers(&hand, lever)?);
            points_wanted = std::iter::once(hand.clone())
                .chain(pose::marker_names(&hand))
                .collect();
        }
        let chain = Chain::named(model.clone(), &chain_name)?;
        let knowledge = match self.knows {
            Knows::Exact => Knowledge::Exact,
            Knows::Shipped => {
                let name = shipped::default_for(&model.name).ok_or_else(|| {
                    Error::Invalid(format!(
                        "no schema is shipped for robot '{}' (shipped: icub, staubli-tx90l); \
                         learn one with `bodyschema train` or use .exact()",
                        model.name
                    ))
                })?;
                Knowledge::Schema(Box::new(shipped::load(name)?))
            }
            Knows::File(p) => Knowledge::Schema(Box::new(Schema::load(&p)?)),
            Knows::Schema(s) => Knowledge::Schema(s),
        };
        if let (Some(_), Knowledge::Schema(s)) = (self.markers, &knowledge) {
            let have = s.points();
            if let Some(m) = points_wanted.iter().find(|p| !have.contains(p)) {
                return Err(Error::Invalid(format!(
                    "pose goals: the schema has no point '{m}' (its points: {}); learn it with \
                     the hand's markers among its points, or use the exact body",
                    have.join(", ")
                )));
            }
        }
        let points: Vec<String> = match (&knowledge, points_wanted.is_empty()) {
            (_, false) => points_wanted,
            (Knowledge::Schema(s), true) => s.points(),
            (Knowledge::Exact, true) => chain.point_names().take(1).map(String::from).collect(),
        };
        let pts: Vec<&str> = points.iter().map(String::as_str).collect();
        let chain = chain.with_points(&pts)?;
        let twin = preset::chain_twin(&chain, &knowledge)?;
        let start = if model.name.starts_with("icub") {
            preset::icub_start(&twin.body)
        } else {
            twin.body.limits.iter().map(|l| l.mid()).collect()
        };
        let restarts = twin.body.random_postures(self.restarts, self.seed);
        let relax = if self.markers.is_some() {
            // Every pulled point within 0.5 mm puts the hand within about 0.6° over a 0.1 m
            // lever; turning the hand far takes more equilibrium substeps than moving it.
            RelaxParams {
                equilibrium_steps: 100,
                reach_tolerance_mm: 0.5,
                ..RelaxParams::default()
            }
        } else {
            RelaxParams::default()
        };
        Ok(Body {
            chain,
            knowledge,
            twin,
            start,
            restarts,
            relax,
            marker_lever_mm: self.markers.map(|m| m * 1e3),
        })
    }
}

/// A robot's body as it knows itself, and the exact description beside it. Immutable; reaches
/// keep their scratch state to themselves, so one `Body` serves many threads.
pub struct Body {
    chain: Chain,
    knowledge: Knowledge,
    twin: Twin,
    start: Vec<f64>,
    restarts: Vec<Vec<f64>>,
    relax: RelaxParams,
    /// The markers' lever (mm) of a body built for pose goals.
    marker_lever_mm: Option<f64>,
}

/// One reach's outcome, in metres and radians.
#[derive(Debug, Clone, PartialEq)]
pub struct Reach {
    /// The final posture (rad, or m for a prismatic joint), in [`Body::joint_names`] order.
    pub q: Vec<f64>,
    /// Where the body model puts the reaching point at `q` (m).
    pub point: [f64; 3],
    /// Where the description puts it (m): the truth for an exact body, the check for a schema.
    pub true_point: [f64; 3],
    /// The body model's distance from the target at the end (m).
    pub residual_m: f64,
    /// How the relaxation ended: reached, or out of reach.
    pub verdict: Verdict,
    /// Imagined restarts it took (0: reached from the start posture).
    pub restarts: usize,
    /// Relaxation steps of the kept relaxation (its motion and equilibrium substeps).
    pub steps: usize,
    /// The imagined restart whose relaxation was kept (`None`: the start posture's).
    pub start: Option<usize>,
}

impl Reach {
    /// Whether the body model reached the target within the reach tolerance.
    pub fn reached(&self) -> bool {
        self.verdict == Verdict::Reached
    }
    /// The description's point from `target` (m).
    pub fn true_miss_m(&self, target: [f64; 3]) -> f64 {
        (0..3)
            .map(|k| (self.true_point[k] - target[k]).powi(2))
            .sum::<f64>()
            .sqrt()
    }
}

impl Body {
    /// A built-in robot (`icub`, `icub-v2`, `staubli-tx90l`, `staubli-rx130b`, ...).
    pub fn builtin(name: &str) -> BodyBuilder {
        BodyBuilder::new(Source::Builtin(name.to_string()))
    }
    /// A URDF robot: the chain from link `base` to link `tip`.
    pub fn urdf(path: impl AsRef<Path>, base: &str, tip: &str) -> BodyBuilder {
        BodyBuilder::new(Source::Urdf {
            path: path.as_ref().to_path_buf(),
            base: base.to_string(),
            tip: tip.to_string(),
        })
    }

    /// Number of joints the body drives.
    pub fn dof(&self) -> usize {
        self.chain.dof()
    }
    /// The driven joints' names, in posture order.
    pub fn joint_names(&self) -> Vec<&str> {
        self.chain.joint_names().collect()
    }
    /// The body's points' names; the first is the one that reaches.
    pub fn point_names(&self) -> Vec<&str> {
        self.chain.point_names().collect()
    }
    /// The exact chain (the description).
    pub fn chain(&self) -> &Chain {
        &self.chain
    }
    /// How the body knows itself.
    pub fn knowledge(&self) -> &Knowledge {
        &self.knowledge
    }
    /// The PMP network of the body model and of the description (mm inside).
    pub fn twin(&self) -> &Twin {
        &self.twin
    }
    /// Where reaches start (rad).
    pub fn start(&self) -> &[f64] {
        &self.start
    }
    /// Reaches start from `q` from now on (within the joint limits).
    pub fn set_start(&mut self, q: &[f64]) -> Result<()> {
        self.twin.body.check_posture(q)?;
        self.start = q.to_vec();
        Ok(())
    }
    /// The relaxation settings (time base, tolerance) every reach uses.
    pub fn relax_params(&self) -> &RelaxParams {
        &self.relax
    }
    /// Sets the relaxation settings every later reach uses, once they validate.
    pub fn set_relax_params(&mut self, p: RelaxParams) -> Result<()> {
        p.validate()?;
        self.relax = p;
        Ok(())
    }

    /// Every point's position by the body model at `q` (m).
    pub fn fk(&self, q: &[f64]) -> Result<Vec<[f64; 3]>> {
        positions_m(&self.twin.body, q)
    }
    /// Every point's position by the description at `q` (m).
    pub fn true_fk(&self, q: &[f64]) -> Result<Vec<[f64; 3]>> {
        positions_m(&self.twin.truth, q)
    }
    /// The body model's Jacobian at `q`: 3 rows per point (m), one column per joint (rad).
    pub fn jacobian(&self, q: &[f64]) -> Result<DMatrix<f64>> {
        let net = &self.twin.body;
        let mut ws = net.workspace();
        net.eval(&mut ws, q)?;
        Ok(&ws.jac * 1e-3)
    }

    /// Reaches `target` (m, the root frame) with the first point, from the start posture.
    pub fn reach(&self, target: [f64; 3]) -> Result<Reach> {
        Ok(self
            .reach_many(&[target])?
            .pop()
            .expect("one reach per target"))
    }

    /// Reaches every target (m), each from the start posture, in parallel on all cores.
    pub fn reach_many(&self, targets: &[[f64; 3]]) -> Result<Vec<Reach>> {
        self.reach_many_from(targets, &self.start)
    }

    /// Reaches every target (m), each from `start` (within the joint limits), in parallel.
    pub fn reach_many_from(&self, targets: &[[f64; 3]], start: &[f64]) -> Result<Vec<Reach>> {
        for (i, t) in targets.iter().enumerate() {
            if !t.iter().all(|v| v.is_finite() && v.abs() <= 1e3) {
                return Err(Error::Invalid(format!(
                    "target {i} {t:?} m: each coordinate must be finite and within ±1000 m"
                )));
            }
        }
        let net = &self.twin.body;
        let goals: Vec<Goal> = targets
            .iter()
            .map(|t| Goal {
                targets: vec![t.map(|v| v * 1e3)],
            })
            .collect();
        let params = BatchParams {
            relax: self.relax.clone(),
            points: vec![net.points[0].clone()],
            stiffness: Stiffness::Isotropic(1.0),
            joint_field: JointField::default(),
            restarts: self.restarts.clone(),
        };
        let results = reach_all(net, &goals, start, &params)?;
        let mut tws = self.twin.truth.workspace();
        results
            .into_iter()
            .map(|r| {
                self.twin.truth.positions(&mut tws, &r.q)?;
                let t = &tws.x;
                Ok(Reach {
                    point: [r.reached[0], r.reached[1], r.reached[2]].map(|v| v * 1e-3),
                    true_point: [t[0], t[1], t[2]].map(|v| v * 1e-3),
                    residual_m: r.residual_mm * 1e-3,
                    verdict: r.verdict,
                    restarts: r.restarts,
                    steps: r.steps,
                    start: r.start,
                    q: r.q,
                })
            })
            .collect()
    }
}

/// The most samples one recorded motion holds.
pub const MAX_MOTION_SAMPLES: usize = 10_000;

/// A recorded motion in SI units: one sample per relaxation step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Motion {
    /// Joints per sample.
    pub dof: usize,
    /// Points per sample, in [`Body::point_names`] order.
    pub n_points: usize,
    /// Time of each sample from the motion's start (s).
    pub t_s: Vec<f64>,
    /// `dof` joint values per sample (rad, or m for a prismatic joint).
    pub q: Vec<f64>,
    /// Three coordinates per point per sample, by the body model (m).
    pub points_m: Vec<f64>,
}

impl Motion {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }
    /// Whether the motion has no samples.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }
    /// The posture of sample `i`.
    pub fn q_at(&self, i: usize) -> &[f64] {
        &self.q[i * self.dof..(i + 1) * self.dof]
    }
    /// Point `p`'s position at sample `i` (m).
    pub fn point_at(&self, i: usize, p: usize) -> [f64; 3] {
        let o = 3 * (i * self.n_points + p);
        [self.points_m[o], self.points_m[o + 1], self.points_m[o + 2]]
    }
    fn of(tr: Trajectory) -> Motion {
        Motion {
            dof: tr.dof,
            n_points: tr.n_points,
            t_s: tr.t,
            q: tr.q,
            points_m: tr.x.into_iter().map(|v| v * 1e-3).collect(),
        }
    }
}

/// What the body imagines a reach would do, without moving: the reach, its motion, and whether
/// the target lies where the body knows itself.
#[derive(Debug, Clone, PartialEq)]
pub struct Imagined {
    /// The reach's outcome: the final posture, where the point ends, and the verdict.
    pub reach: Reach,
    /// The motion from the start posture to the reach's end ([`Body::motion_from`]).
    pub motion: Motion,
    /// The target lies in the schema's training volume widened by
    /// [`crate::schema::eval::MARGIN_MM`] (always for an exact body). Outside it a schema's
    /// "reached" is extrapolation.
    pub trusted: bool,
}

impl Imagined {
    /// Reached in the body model, where the body model is trusted: a plan to act on.
    pub fn feasible(&self) -> bool {
        self.reach.reached() && self.trusted
    }
}

impl Body {
    /// Each joint's limits (min, max), in [`Body::joint_names`] order.
    pub fn limits(&self) -> Vec<(f64, f64)> {
        self.twin
            .body
            .limits
            .iter()
            .map(|l| (l.min, l.max))
            .collect()
    }

    /// `count` postures drawn uniformly within the joint limits (seeded).
    pub fn random_postures(&self, count: usize, seed: u64) -> Vec<Vec<f64>> {
        self.twin.body.random_postures(count, seed)
    }

    /// The volume where the body model is trusted: a schema's training box (m: min, max), or
    /// `None` for an exact body or a schema learnt over the whole joint range.
    pub fn trusted_box_m(&self) -> Option<([f64; 3], [f64; 3])> {
        self.trusted_box_mm().map(|b| {
            (
                [b[0], b[2], b[4]].map(|v| v * 1e-3),
                [b[1], b[3], b[5]].map(|v| v * 1e-3),
            )
        })
    }

    fn trusted_box_mm(&self) -> Option<crate::schema::eval::Box6> {
        match &self.knowledge {
            Knowledge::Schema(s) => crate::schema::eval::training_box_mm(s),
            Knowledge::Exact => None,
        }
    }

    /// Reaches `target` (m) like [`Body::reach`] and records the motion at `rate_hz` samples per
    /// second of the time base (at least 4 steps; fewer than [`MAX_MOTION_SAMPLES`]).
    pub fn motion(&self, target: [f64; 3], rate_hz: f64) -> Result<(Reach, Motion)> {
        self.motion_from(target, &self.start, rate_hz)
    }

    /// [`Body::motion`] from `start`. The motion always starts at `start`: the relaxation's own
    /// motion when it reaches from there; when only an imagined restart reached, a minimum-jerk
    /// motion in joint space from `start` to the posture that restart found.
    pub fn motion_from(
        &self,
        target: [f64; 3],
        start: &[f64],
        rate_hz: f64,
    ) -> Result<(Reach, Motion)> {
        let steps = self.motion_steps(rate_hz)?;
        let kept = self
            .reach_many_from(&[target], start)?
            .pop()
            .expect("one reach per target");
        if kept.start.is_some() {
            let m = self.joint_motion(start, &kept.q, steps)?;
            return Ok((kept, m));
        }
        let hand = self.twin.body.points[0].clone();
        let (reach, tr) = self.record(&[(hand, target.map(|v| v * 1e3))], start, steps)?;
        Ok((
            Reach {
                restarts: kept.restarts,
                ..reach
            },
            Motion::of(tr),
        ))
    }

    /// A minimum-jerk motion in joint space from `q0` to `q1` over the time base's duration,
    /// `steps` intervals, with the body model's points.
    fn joint_motion(&self, q0: &[f64], q1: &[f64], steps: usize) -> Result<Motion> {
        let net = &self.twin.body;
        let tau = self.relax.time_base.duration();
        let mut ws = net.workspace();
        let mut m = Motion {
            dof: net.dof(),
            n_points: net.n_points(),
            ..Motion::default()
        };
        let mut q = vec![0.0; q0.len()];
        for k in 0..=steps {
            let s = k as f64 / steps as f64;
            let h = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
            for (j, v) in q.iter_mut().enumerate() {
                // The last sample is the reach's posture exactly, not within rounding.
                *v = if k == steps {
                    q1[j]
                } else {
                    q0[j] + h * (q1[j] - q0[j])
                };
            }
            net.positions(&mut ws, &q)?;
            m.t_s.push(tau * s);
            m.q.extend_from_slice(&q);
            m.points_m.extend(ws.x.iter().map(|v| v * 1e-3));
        }
        Ok(m)
    }

    /// Checks that motions sampled at `rate_hz` can be recorded: a rate > 0 that makes fewer
    /// than [`MAX_MOTION_SAMPLES`] samples over the time base.
    pub fn check_motion_rate(&self, rate_hz: f64) -> Result<()> {
        self.motion_steps(rate_hz).map(|_| ())
    }

    /// Relaxation steps of a motion sampled at `rate_hz`.
    fn motion_steps(&self, rate_hz: f64) -> Result<usize> {
        let tau = self.relax.time_base.duration();
        let samples = (tau * rate_hz).ceil();
        if !(rate_hz.is_finite() && rate_hz > 0.0) || samples >= MAX_MOTION_SAMPLES as f64 {
            return Err(Error::Invalid(format!(
                "motion rate {rate_hz} Hz over {tau} s: give a rate > 0 that makes fewer than \
                 {MAX_MOTION_SAMPLES} samples"
            )));
        }
        Ok((samples as usize).max(4))
    }

    /// One relaxation from `q0` toward `targets` (point, mm) in `steps` motion steps, recorded.
    /// The reach's first point is the first target's.
    fn record(
        &self,
        targets: &[(String, [f64; 3])],
        q0: &[f64],
        steps: usize,
    ) -> Result<(Reach, Trajectory)> {
        let net = &self.twin.body;
        let fields = Fields {
            attractors: targets
                .iter()
                .map(|(p, t)| Attractor::new(net, p, *t, Stiffness::Isotropic(1.0)))
                .collect::<Result<_>>()?,
            joint: JointField::default(),
        };
        let params = RelaxParams {
            steps,
            ..self.relax.clone()
        };
        let mut tr = Trajectory::default();
        let mut relax = Relaxation::new(net);
        let s = relax.relax(&fields, q0, &params, Some(&mut tr))?;
        let q = relax.posture().to_vec();
        let h = 3 * net.point_index(&targets[0].0)?;
        let x = &relax.points()[h..h + 3];
        let mut tws = self.twin.truth.workspace();
        self.twin.truth.positions(&mut tws, &q)?;
        let reach = Reach {
            point: [x[0], x[1], x[2]].map(|v| v * 1e-3),
            true_point: [tws.x[h], tws.x[h + 1], tws.x[h + 2]].map(|v| v * 1e-3),
            residual_m: s.residual_mm * 1e-3,
            verdict: s.verdict,
            restarts: 0,
            steps: s.steps,
            start: None,
            q,
        };
        Ok((reach, tr))
    }

    /// The paper's imagination: the reach run in the body model only, from `start`, with its
    /// motion and whether the target is where the model may be trusted.
    pub fn imagine(&self, target: [f64; 3], start: &[f64], rate_hz: f64) -> Result<Imagined> {
        let (reach, motion) = self.motion_from(target, start, rate_hz)?;
        let trusted = crate::schema::eval::within(&self.trusted_box_mm(), target.map(|v| v * 1e3));
        Ok(Imagined {
            reach,
            motion,
            trusted,
        })
    }
}

/// A pose goal: where the hand point goes (m, the root frame) and which way the hand faces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseGoal {
    /// Where the hand point goes (m, the root frame).
    pub position_m: [f64; 3],
    /// Which way the hand faces.
    pub orientation: Orientation,
}

/// One pose reach's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseReach {
    /// The posture, and the hand point's position by the body model and by the description.
    pub reach: Reach,
    /// The orientation's error by the body model (rad).
    pub orientation_error_rad: f64,
    /// The orientation's error by the description (rad).
    pub true_orientation_error_rad: f64,
}

impl PoseReach {
    /// The description's hand within `mm` of the goal's position and `deg` of its orientation.
    pub fn within(&self, goal: &PoseGoal, mm: f64, deg: f64) -> bool {
        self.reach.true_miss_m(goal.position_m) * 1e3 <= mm
            && self.true_orientation_error_rad.to_degrees() <= deg
    }
}

impl Body {
    /// Reaches every pose goal, each from the start posture, in parallel on all cores. Needs a
    /// body built with [`BodyBuilder::pose_goals`]. A goal is reached when the hand point and
    /// every marker it pulls are within the reach tolerance.
    pub fn reach_pose(&self, goals: &[PoseGoal]) -> Result<Vec<PoseReach>> {
        self.reach_pose_from(goals, &self.start)
    }

    /// [`Body::reach_pose`] from `start`.
    pub fn reach_pose_from(&self, goals: &[PoseGoal], start: &[f64]) -> Result<Vec<PoseReach>> {
        let lever_mm = self.marker_lever_mm()?;
        let net = &self.twin.body;
        let hand = net.points[0].clone();
        let markers = pose::marker_names(&hand);
        // Goals pulling the same markers share one batch.
        let mut batches: std::collections::BTreeMap<Vec<usize>, Vec<usize>> = Default::default();
        let mut targets = Vec::with_capacity(goals.len());
        for (i, g) in goals.iter().enumerate() {
            let (axes, t) = pose_targets(i, g, lever_mm)?;
            batches.entry(axes).or_default().push(i);
            targets.push(t);
        }
        let mut out: Vec<Option<PoseReach>> = vec![None; goals.len()];
        for (axes, members) in batches {
            let points: Vec<String> = std::iter::once(hand.clone())
                .chain(axes.iter().map(|&a| markers[a].clone()))
                .collect();
            let params = BatchParams {
                relax: self.relax.clone(),
                points,
                stiffness: Stiffness::Isotropic(1.0),
                joint_field: JointField::default(),
                restarts: self.restarts.clone(),
            };
            let batch: Vec<Goal> = members
                .iter()
                .map(|&i| Goal {
                    targets: targets[i].clone(),
                })
                .collect();
            let results = reach_all(net, &batch, start, &params)?;
            let mut ws = (net.workspace(), self.twin.truth.workspace());
            for (&i, r) in members.iter().zip(results) {
                let (orientation_error_rad, true_orientation_error_rad) =
                    self.orientation_errors(&goals[i].orientation, &r.q, &mut ws)?;
                let tws = &ws.1;
                out[i] = Some(PoseReach {
                    orientation_error_rad,
                    true_orientation_error_rad,
                    reach: Reach {
                        point: [r.reached[0], r.reached[1], r.reached[2]].map(|v| v * 1e-3),
                        true_point: [tws.x[0], tws.x[1], tws.x[2]].map(|v| v * 1e-3),
                        residual_m: r.residual_mm * 1e-3,
                        verdict: r.verdict,
                        restarts: r.restarts,
                        steps: r.steps,
                        start: r.start,
                        q: r.q,
                    },
                });
            }
        }
        Ok(out
            .into_iter()
            .map(|r| r.expect("every goal in a batch"))
            .collect())
    }
}

impl Body {
    /// Reaches one pose goal like [`Body::reach_pose`] from `start` and records the motion at
    /// `rate_hz`, starting at `start` (as [`Body::motion_from`]).
    pub fn pose_motion_from(
        &self,
        goal: &PoseGoal,
        start: &[f64],
        rate_hz: f64,
    ) -> Result<(PoseReach, Motion)> {
        let steps = self.motion_steps(rate_hz)?;
        let lever_mm = self.marker_lever_mm()?;
        let kept = self
            .reach_pose_from(std::slice::from_ref(goal), start)?
            .pop()
            .expect("one reach per goal");
        if kept.reach.start.is_some() {
            let m = self.joint_motion(start, &kept.reach.q, steps)?;
            return Ok((kept, m));
        }
        let (axes, targets) = pose_targets(0, goal, lever_mm)?;
        let net = &self.twin.body;
        let hand = net.points[0].clone();
        let markers = pose::marker_names(&hand);
        let named: Vec<(String, [f64; 3])> = std::iter::once(hand)
            .chain(axes.iter().map(|&a| markers[a].clone()))
            .zip(targets)
            .collect();
        let (reach, tr) = self.record(&named, start, steps)?;
        let reach = Reach {
            restarts: kept.reach.restarts,
            ..reach
        };
        let (orientation_error_rad, true_orientation_error_rad) = self.orientation_errors(
            &goal.orientation,
            &reach.q,
            &mut (net.workspace(), self.twin.truth.workspace()),
        )?;
        Ok((
            PoseReach {
                reach,
                orientation_error_rad,
                true_orientation_error_rad,
            },
            Motion::of(tr),
        ))
    }

    fn marker_lever_mm(&self) -> Result<f64> {
        self.marker_lever_mm.ok_or_else(|| {
            Error::Invalid(
                "pose goals: build the body with .pose_goals(lever_m) (markers on its hand)".into(),
            )
        })
    }

    /// The orientation's error at `q` by the body model and by the description (rad); `ws`
    /// (the model's and the description's workspaces) is left holding both at `q`.
    fn orientation_errors(
        &self,
        o: &Orientation,
        q: &[f64],
        ws: &mut (NetworkWorkspace, NetworkWorkspace),
    ) -> Result<(f64, f64)> {
        let (bws, tws) = ws;
        self.twin.body.positions(bws, q)?;
        self.twin.truth.positions(tws, q)?;
        let frame = |x: &[f64]| {
            let pt = |k: usize| [x[3 * k], x[3 * k + 1], x[3 * k + 2]];
            (pt(0), [pt(1), pt(2), pt(3)])
        };
        let (bp, bm) = frame(&bws.x);
        let (tp, tm) = frame(&tws.x);
        Ok((o.error(bp, bm), o.error(tp, tm)))
    }
}

/// The hand's and its pulled markers' targets (mm) for pose goal `i`, and which marker axes
/// it pulls.
fn pose_targets(i: usize, g: &PoseGoal, lever_mm: f64) -> Result<(Vec<usize>, Vec<[f64; 3]>)> {
    if !g.position_m.iter().all(|v| v.is_finite() && v.abs() <= 1e3) {
        return Err(Error::Invalid(format!(
            "pose goal {i}: position {:?} m must be finite and within ±1000 m",
            g.position_m
        )));
    }
    let p = nalgebra::Vector3::from(g.position_m) * 1e3;
    let offsets = g.orientation.marker_offsets(lever_mm);
    let mut t = vec![[p.x, p.y, p.z]];
    t.extend(
        offsets
            .iter()
            .map(|(_, d)| [p.x + d.x, p.y + d.y, p.z + d.z]),
    );
    Ok((offsets.iter().map(|(a, _)| *a).collect(), t))
}

impl BodyBuilder {
    fn new(source: Source) -> BodyBuilder {
        BodyBuilder {
            source,
            chain: None,
            points: Vec::new(),
            knows: Knows::Exact,
            restarts: 10,
            seed: 1,
            markers: None,
        }
    }
}

fn positions_m(net: &crate::pmp::PmpNetwork, q: &[f64]) -> Result<Vec<[f64; 3]>> {
    let mut ws = net.workspace();
    net.positions(&mut ws, q)?;
    Ok(ws
        .x
        .chunks_exact(3)
        .map(|p| [p[0] * 1e-3, p[1] * 1e-3, p[2] * 1e-3])
        .collect())
}
