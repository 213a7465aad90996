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

use std::path::Path;

use nalgebra::DMatrix;

use crate::error::{Error, Result};
use crate::kinematics::Chain;
use crate::pmp::JointField;
use crate::pmp::Stiffness;
use crate::pmp::batch::{BatchParams, Goal, reach_all};
use crate::pmp::preset::Twin;
use crate::schema::Schema;
use crate::schema::eval::Box6;

mod builder;
mod goals;
mod motion;
mod pose;
mod pose_path;
mod pose_polish;
mod spec;
pub mod start;
mod sureness;
pub mod targets;
mod tuning;

use builder::Given;
pub use builder::{BodyBuilder, load_robot};
pub use goals::{Approach, Extrapolation, PointGoals, PointsReach, Recording};
pub use motion::{Imagined, MAX_MOTION_SAMPLES, Motion};
pub use pose::{MIN_POSE_TOLERANCE, PoseGoal, PoseReach, PoseTolerance};
pub use pose_path::{
    BRANCH_FACTOR, BRANCH_FLOOR_RAD, PathBreak, PosePath, PosePathStep, on_branch,
};
pub use spec::{ArmsSpec, BodySpec, Knows};
pub use sureness::Sureness;
pub use tuning::Tuning;

// The PMP core's words the front door speaks: a reach's verdict, a pose goal's orientation, the
// arms, how a body knows itself, its relaxation settings, a held tool, and the largest target.
pub use crate::io::trajectory::RobotSource;
pub use crate::pmp::field::MAX_TARGET_MM;
pub use crate::pmp::orientation::Orientation;
pub use crate::pmp::preset::{Arms, Knowledge};
pub use crate::pmp::timebase::MAX_TAU_S;
pub use crate::pmp::tool::RigidTool;
pub use crate::pmp::{RelaxParams, Verdict};

/// A robot's body as it knows itself, and the exact description beside it. Immutable; reaches
/// keep their scratch state to themselves, so one `Body` serves many threads.
pub struct Body {
    /// The robot the spec named (a trajectory file names it); `None` for a description given
    /// in memory.
    robot: Option<RobotSource>,
    chain: Chain,
    knowledge: Knowledge,
    twin: Twin,
    start: Vec<f64>,
    restarts: Vec<Vec<f64>>,
    relax: RelaxParams,
    /// Where each of the body model's points is trusted (mm; `None`: everywhere), in
    /// [`Body::point_names`] order.
    trusted: Vec<Option<Box6>>,
    /// The points a goal pulls by default ([`Body::goal_points`]).
    hands: Vec<String>,
    /// A held stick's grip (right − left palm, mm), which its goals keep.
    grip_mm: Option<[f64; 3]>,
    /// The markers' lever (mm) of a body built for pose goals.
    marker_lever_mm: Option<f64>,
    /// Where the body model holds those markers: what a pose goal's marker targets follow.
    marker_frame: Option<crate::pmp::orientation::MarkerFrame>,
    /// How close pose goals are reached.
    pose_tolerance: PoseTolerance,
    /// The posture a pose reach moves toward within its null space, if any.
    pose_rest: Option<Vec<f64>>,
    /// How sure the schema is of its numbers, where its file recorded it and it takes the
    /// chain's joints.
    posterior: Option<crate::schema::uncertainty::Posterior>,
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
    /// How sure the body model is of where the point ends, against the reach tolerance
    /// ([`Sureness`]); `None` without a posterior (the exact body, an MLP).
    pub sureness: Option<Sureness>,
}

impl Reach {
    /// A batch reach's result in SI, with the description's point `true_mm` (mm).
    fn of(r: crate::pmp::batch::ReachResult, true_mm: &[f64]) -> Reach {
        Reach {
            point: [r.reached[0], r.reached[1], r.reached[2]].map(|v| v * 1e-3),
            true_point: [true_mm[0], true_mm[1], true_mm[2]].map(|v| v * 1e-3),
            residual_m: r.residual_mm * 1e-3,
            verdict: r.verdict,
            restarts: r.restarts,
            steps: r.steps,
            start: r.start,
            q: r.q,
            sureness: None,
        }
    }

    /// Whether the body model reached the target within the reach tolerance.
    pub fn reached(&self) -> bool {
        self.verdict == Verdict::Reached
    }
    /// Whether the schema is unsure where the point ends ([`Sureness::unsure`]); false without a
    /// posterior.
    pub fn unsure(&self) -> bool {
        self.sureness.as_ref().is_some_and(|s| s.unsure)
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
        BodySpec::builtin(name).builder()
    }
    /// A description already loaded (a built-in robot's, a URDF's, a body as it really is). A
    /// trajectory file of such a body names no robot: the caller knows where it came from.
    pub fn of_model(model: &std::sync::Arc<crate::kinematics::Model>) -> BodyBuilder {
        BodyBuilder::given(Given::Model(model.clone()))
    }
    /// One chain of a description already loaded, with the chain's points (unless
    /// [`BodyBuilder::points`] names others). Its trajectory files name no robot.
    pub fn of_chain(chain: &Chain) -> BodyBuilder {
        BodyBuilder::given(Given::Chain(chain.clone()))
    }
    /// A URDF robot: the chain from link `base` to link `tip`.
    pub fn urdf(path: impl AsRef<Path>, base: &str, tip: &str) -> BodyBuilder {
        Body::urdf_tips(path, base, &[tip])
    }
    /// A URDF robot with several tips: one chain from `base` to each (the body drives the
    /// first unless [`BodyBuilder::chain`] names another).
    pub fn urdf_tips(path: impl AsRef<Path>, base: &str, tips: &[&str]) -> BodyBuilder {
        BodySpec::urdf(path.as_ref(), base, tips).builder()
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
        self.twin.body.points.iter().map(String::as_str).collect()
    }
    /// The exact chain (the description).
    pub fn chain(&self) -> &Chain {
        &self.chain
    }
    /// How the body knows itself.
    pub fn knowledge(&self) -> &Knowledge {
        &self.knowledge
    }
    /// The schema the body knows itself by; `None` for the exact body.
    pub fn schema(&self) -> Option<&Schema> {
        match &self.knowledge {
            Knowledge::Schema(s) => Some(s),
            Knowledge::Exact => None,
        }
    }
    /// The body's motor spaces (the PMP network's segments, e.g. the iCub's `torso`,
    /// `right_arm`, `left_arm`, or one chain), each with its joints, in posture order.
    pub fn segments(&self) -> Vec<(&str, &[String])> {
        self.twin
            .body
            .segments
            .iter()
            .map(|s| (s.name.as_str(), s.joints.as_slice()))
            .collect()
    }
    /// The PMP network of the body model and of the description (mm inside).
    pub fn twin(&self) -> &Twin {
        &self.twin
    }
    /// The imagined restart postures a reach tries, in order, while its goal is not reached.
    pub fn restart_postures(&self) -> &[Vec<f64>] {
        &self.restarts
    }
    /// Where reaches start (rad).
    pub fn start(&self) -> &[f64] {
        &self.start
    }
    /// Checks that `q` is a posture of the body: one finite value per joint, each within its
    /// limits (the error names the joint).
    pub fn check_posture(&self, q: &[f64]) -> Result<()> {
        self.twin.body.check_posture(q)
    }
    /// Reaches start from `q` from now on (within the joint limits).
    pub fn set_start(&mut self, q: &[f64]) -> Result<()> {
        self.check_posture(q)?;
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
            if !t
                .iter()
                .all(|v| v.is_finite() && v.abs() * 1e3 <= MAX_TARGET_MM)
            {
                return Err(Error::Invalid(format!(
                    "target {i} {t:?} m: each coordinate must be finite and within ±{} m",
                    MAX_TARGET_MM * 1e-3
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
            points: vec![self.hands[0].clone()],
            stiffness: Stiffness::Isotropic(1.0),
            joint_field: JointField::default(),
            restarts: self.restarts.clone(),
        };
        let results = reach_all(net, &goals, start, &params)?;
        let hand = 3 * self.twin.truth.point_index(&self.hands[0])?;
        let mut tws = self.twin.truth.workspace();
        results
            .into_iter()
            .map(|r| {
                self.twin.truth.positions(&mut tws, &r.q)?;
                let mut reach = Reach::of(r, &tws.x[hand..hand + 3]);
                reach.sureness =
                    self.sureness_at(&reach.q, &self.hands[..1], self.relax.reach_tolerance_mm)?;
                Ok(reach)
            })
            .collect()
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
