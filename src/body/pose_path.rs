//! A path of nearby pose goals (a Cartesian trajectory sampled every few millimetres), followed
//! on one branch. Each goal after the first is reached from the last one's posture, with no
//! restart (polished from it, or relaxed then polished when the polish alone falls short), and
//! judged against the least joint motion its step requires: a posture that moves a
//! joint much farther has changed branch (a flip), and the path ends there with the reason,
//! rather than handing a flip to a controller.

use super::pose::{handover, pose_targets};
use super::{Body, PoseGoal, PoseReach, Tuning};
use crate::error::{Error, Result};
use crate::pmp::batch::ReachResult;
use crate::pmp::network::NetworkWorkspace;
use crate::pmp::orientation;
use crate::pmp::polish::{NullSpaceParams, PolishParams, PolishSummary, Polisher};
use crate::pmp::relax::Relaxation;
use crate::pmp::{Attractor, Fields, JointField, Stiffness, Verdict};

/// A step changes branch when a joint moves more than this many times the largest least motion
/// the step requires of a joint, plus [`BRANCH_FLOOR_RAD`].
pub const BRANCH_FACTOR: f64 = 5.0;

/// The motion (rad) a step may take beyond [`BRANCH_FACTOR`] times its least motion: a redundant
/// arm's drift toward its rest posture within the null space, which the least motion does not
/// count. Far below any flip (an elbow or a wrist turning over moves a joint by a large fraction
/// of π).
pub const BRANCH_FLOOR_RAD: f64 = 0.05;

/// A path step's drift toward the rest posture: one short step, well inside
/// [`BRANCH_FLOOR_RAD`], so a posture that starts far from its rest settles over many goals
/// rather than jumping at one.
const PATH_NULL_SPACE: NullSpaceParams = NullSpaceParams {
    max_step_rad: 0.02,
    max_iterations: 1,
};

/// One goal of a path, reached.
#[derive(Debug, Clone, PartialEq)]
pub struct PosePathStep {
    /// The reach, its errors measured at its posture.
    pub reach: PoseReach,
    /// The largest joint motion from the previous goal's posture (rad); 0 for the first goal.
    pub jump_rad: f64,
    /// The joint that moved most, in [`Body::joint_names`] order.
    pub joint: usize,
    /// The largest motion of a joint that the step requires by the linearised body at the
    /// previous goal's posture (rad): the least-norm joint motion that carries the hand to the
    /// goal; 0 for the first goal.
    pub required_rad: f64,
}

/// Where a path ends short of its last goal, and why.
#[derive(Debug, Clone, PartialEq)]
pub enum PathBreak {
    /// Goal `goal` was not reached within the pose tolerance from the previous goal's posture
    /// (the first goal: from the start posture and every restart).
    Unreached {
        /// The goal's index.
        goal: usize,
        /// The body model's hand from the goal's position at the best posture found (m).
        position_error_m: f64,
        /// Its orientation's error there (rad).
        orientation_error_rad: f64,
    },
    /// Goal `goal` was reached only by a jump: no posture near the previous one holds it.
    Jump {
        /// The goal's index.
        goal: usize,
        /// The joint that jumped.
        joint: String,
        /// How far it moved (rad).
        jump_rad: f64,
        /// The largest motion the step required of a joint (rad).
        required_rad: f64,
    },
}

impl std::fmt::Display for PathBreak {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PathBreak::Unreached {
                goal,
                position_error_m,
                orientation_error_rad,
            } => write!(
                f,
                "goal {goal} is not reached from {} ({:.3e} mm, {:.3e}° off): no continuous \
                 solution there",
                if *goal == 0 {
                    "the start posture or any restart"
                } else {
                    "the previous goal's posture"
                },
                position_error_m * 1e3,
                orientation_error_rad.to_degrees()
            ),
            PathBreak::Jump {
                goal,
                joint,
                jump_rad,
                required_rad,
            } => write!(
                f,
                "goal {goal} is reached only by a jump of joint {joint} ({:.2}°, where the step \
                 requires {:.3}°): no continuous solution there",
                jump_rad.to_degrees(),
                required_rad.to_degrees()
            ),
        }
    }
}

/// A path's outcome: the goals reached on one branch, in order, and where it broke.
#[derive(Debug, Clone, PartialEq)]
pub struct PosePath {
    /// One step per goal reached continuously, from the first goal on.
    pub steps: Vec<PosePathStep>,
    /// Why the path ends before its last goal; `None`: every goal was reached on one branch.
    pub broken: Option<PathBreak>,
}

impl PosePath {
    /// Whether every goal was reached on one branch.
    pub fn complete(&self) -> bool {
        self.broken.is_none()
    }
}

/// Whether a step that moved a joint `jump_rad` is on the branch, when it requires
/// `required_rad`.
pub fn on_branch(jump_rad: f64, required_rad: f64) -> bool {
    jump_rad <= BRANCH_FACTOR * required_rad + BRANCH_FLOOR_RAD
}

/// The scratch state of one path: a relaxation, a polisher and the two bodies' workspaces.
struct Follower<'n> {
    relaxation: Relaxation<'n>,
    polisher: Polisher<'n>,
    ws: (NetworkWorkspace, NetworkWorkspace),
    relax: crate::pmp::RelaxParams,
    tolerance: super::PoseTolerance,
}

/// One candidate posture for a goal: its polish's outcome and the relaxation steps taken.
struct Candidate {
    q: Vec<f64>,
    polish: PolishSummary,
    steps: usize,
    jump: (f64, usize),
}

impl Body {
    /// Follows a path of nearby pose goals from `start`. The first goal is reached as
    /// [`Body::reach_pose_from`] reaches it (restarts allowed); each later one from the previous
    /// goal's posture, with no restart: polished from it to the pose tolerance (and toward the
    /// rest posture, [`Body::set_pose_rest`]), or relaxed then polished where the polish alone
    /// falls short. A step is kept when it is reached and no
    /// joint moves more than [`on_branch`] allows; otherwise the path ends there and
    /// [`PosePath::broken`] says why.
    ///
    /// Needs a body built with [`BodyBuilder::pose_goals`](super::BodyBuilder::pose_goals).
    pub fn reach_pose_path(&self, goals: &[PoseGoal], start: &[f64]) -> Result<PosePath> {
        self.reach_pose_path_tuned(goals, start, &Tuning::default())
    }

    /// [`Body::reach_pose_path`] relaxing as `t` says and to `t.pose_tolerance` (the body's own
    /// unless given); its restarts serve the first goal only.
    pub fn reach_pose_path_tuned(
        &self,
        goals: &[PoseGoal],
        start: &[f64],
        t: &Tuning,
    ) -> Result<PosePath> {
        let (relax, _) = self.tuned(t)?;
        let tolerance = t.pose_tolerance.unwrap_or(self.pose_tolerance);
        let lever_mm = self.marker_lever_mm()?;
        let frame = self.marker_frame()?;
        if goals.is_empty() {
            return Err(Error::Invalid("pose path: no goal given".into()));
        }
        let targets = goals
            .iter()
            .enumerate()
            .map(|(i, g)| pose_targets(i, g, &frame))
            .collect::<Result<Vec<_>>>()?;
        let first = self
            .reach_pose_tuned(&goals[..1], start, t)?
            .pop()
            .expect("one goal, one reach");
        if !first.reach.reached() {
            return Ok(PosePath {
                steps: Vec::new(),
                broken: Some(unreached(0, &goals[0], &first)),
            });
        }
        let net = &self.twin.body;
        let mut f = Follower {
            relaxation: Relaxation::new(net),
            polisher: Polisher::new(net),
            ws: (net.workspace(), self.twin.truth.workspace()),
            relax: handover(&relax),
            tolerance,
        };
        let polish = super::pose::polish_within(&tolerance, lever_mm);
        let mut q_prev = first.reach.q.clone();
        let mut steps = vec![PosePathStep {
            reach: first,
            jump_rad: 0.0,
            joint: 0,
            required_rad: 0.0,
        }];
        for (k, (axes, t)) in targets.iter().enumerate().skip(1) {
            let fields = self.pose_fields(axes, t)?;
            let t0 = std::time::Instant::now();
            let required = f
                .polisher
                .least_motion(&fields, &q_prev)?
                .iter()
                .fold(0.0f64, |m, v| m.max(v.abs()));
            let c = self.path_step(&mut f, &fields, &q_prev, &polish, required)?;
            let reach = self.candidate_reach(&mut f, &goals[k], &c, t0)?;
            if !reach.reach.reached() {
                return Ok(PosePath {
                    steps,
                    broken: Some(unreached(k, &goals[k], &reach)),
                });
            }
            if !on_branch(c.jump.0, required) {
                let joint = self.joint_names()[c.jump.1].to_string();
                return Ok(PosePath {
                    steps,
                    broken: Some(PathBreak::Jump {
                        goal: k,
                        joint,
                        jump_rad: c.jump.0,
                        required_rad: required,
                    }),
                });
            }
            q_prev.copy_from_slice(&c.q);
            steps.push(PosePathStep {
                reach,
                jump_rad: c.jump.0,
                joint: c.jump.1,
                required_rad: required,
            });
        }
        Ok(PosePath {
            steps,
            broken: None,
        })
    }

    /// The largest motion of a joint (rad) that reaching `goal` from posture `q` requires by the
    /// linearised body model at `q`: the least-norm joint motion that carries the hand and its
    /// markers to the goal. What [`on_branch`] weighs a step against.
    pub fn pose_least_motion_rad(&self, goal: &PoseGoal, q: &[f64]) -> Result<f64> {
        let (axes, t) = pose_targets(0, goal, &self.marker_frame()?)?;
        let fields = self.pose_fields(&axes, &t)?;
        let mut polisher = Polisher::new(&self.twin.body);
        Ok(polisher
            .least_motion(&fields, q)?
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs())))
    }

    /// The attractors of one pose goal: the hand and the marker axes it pulls, to `targets`
    /// (mm).
    pub(super) fn pose_fields(&self, axes: &[usize], targets: &[[f64; 3]]) -> Result<Fields> {
        let net = &self.twin.body;
        let hand = &self.hands[0];
        let markers = orientation::marker_names(hand);
        let points = std::iter::once(hand).chain(axes.iter().map(|&a| &markers[a]));
        Ok(Fields {
            attractors: points
                .zip(targets)
                .map(|(p, t)| Attractor::new(net, p, *t, Stiffness::Isotropic(1.0)))
                .collect::<Result<_>>()?,
            joint: JointField::default(),
        })
    }

    /// One path step from `q_prev`: polished from it first, since the polish's least-squares
    /// steps make the least joint motion the step needs (a continuation); when that misses the
    /// tolerance or leaves the branch (a step past the polish's reach), relaxed from `q_prev` and
    /// then polished, and the better kept.
    fn path_step(
        &self,
        f: &mut Follower,
        fields: &Fields,
        q_prev: &[f64],
        polish: &PolishParams,
        required: f64,
    ) -> Result<Candidate> {
        let mut q = q_prev.to_vec();
        let p = self.polish_toward_rest(&mut f.polisher, fields, &mut q, polish)?;
        let polished = Candidate {
            jump: largest_move(q_prev, &q),
            q,
            polish: p,
            steps: 0,
        };
        let good = |c: &Candidate| {
            c.polish.worst_mm <= polish.tolerance_mm && on_branch(c.jump.0, required)
        };
        if good(&polished) {
            return Ok(polished);
        }
        let r = f.relaxation.relax(fields, q_prev, &f.relax, None)?;
        let mut q = f.relaxation.posture().to_vec();
        let p = self.polish_toward_rest(&mut f.polisher, fields, &mut q, polish)?;
        let relaxed = Candidate {
            jump: largest_move(q_prev, &q),
            q,
            polish: p,
            steps: r.steps,
        };
        if good(&relaxed) {
            return Ok(relaxed);
        }
        // Neither met the tolerance: the better one polished on, with many more steps, for a
        // posture where joints pressed against their limits slow the polish down.
        let mut best = if relaxed.polish.worst_mm < polished.polish.worst_mm {
            relaxed
        } else {
            polished
        };
        let longer = PolishParams {
            max_iterations: 10 * polish.max_iterations,
            ..*polish
        };
        let p = self.polish_toward_rest(&mut f.polisher, fields, &mut best.q, &longer)?;
        best.polish = p;
        best.jump = largest_move(q_prev, &best.q);
        Ok(best)
    }

    /// Polishes `q` to `polish`'s tolerance, then toward the rest posture if the body has one.
    fn polish_toward_rest(
        &self,
        polisher: &mut Polisher,
        fields: &Fields,
        q: &mut [f64],
        polish: &PolishParams,
    ) -> Result<PolishSummary> {
        let p = polisher.polish(fields, q, polish)?;
        match &self.pose_rest {
            Some(rest) if p.worst_mm <= polish.tolerance_mm => {
                polisher.rest_in_null_space(fields, q, rest, polish, &PATH_NULL_SPACE)
            }
            _ => Ok(p),
        }
    }

    /// A path step's candidate as a pose reach, its errors measured at its posture.
    fn candidate_reach(
        &self,
        f: &mut Follower,
        goal: &PoseGoal,
        c: &Candidate,
        t0: std::time::Instant,
    ) -> Result<PoseReach> {
        let net = &self.twin.body;
        net.positions(&mut f.ws.0, &c.q)?;
        let hand = 3 * net.point_index(&self.hands[0])?;
        let r = ReachResult {
            reached: f.ws.0.x[hand..hand + 3].to_vec(),
            residual_mm: c.polish.worst_mm,
            verdict: Verdict::Reached,
            steps: c.steps,
            restarts: 0,
            start: None,
            time_us: t0.elapsed().as_secs_f64() * 1e6,
            q: c.q.clone(),
        };
        self.pose_reach_of(goal, r, &f.tolerance, &mut f.ws)
    }
}

/// The largest joint motion between two postures (rad) and its joint.
fn largest_move(a: &[f64], b: &[f64]) -> (f64, usize) {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .enumerate()
        .fold((0.0, 0), |m, (j, d)| if d > m.0 { (d, j) } else { m })
}

/// The break of a goal not reached.
fn unreached(goal: usize, g: &PoseGoal, r: &PoseReach) -> PathBreak {
    let miss = (0..3)
        .map(|k| (r.reach.point[k] - g.position_m[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    PathBreak::Unreached {
        goal,
        position_error_m: miss,
        orientation_error_rad: r.orientation_error_rad,
    }
}
