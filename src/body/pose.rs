//! Pose goals: the hand's position and orientation, pulled through markers on its frame.

use super::{Body, Motion, PointGoals, Reach};
use crate::error::{Error, Result};
use crate::pmp::network::NetworkWorkspace;
use crate::pmp::orientation::{self, MarkerFrame, Orientation};
use crate::pmp::polish::PolishParams;
use crate::pmp::{JointField, Stiffness, Verdict};

/// How close a pose goal is reached: the hand's position and its orientation, by the body
/// model. A pose reach relaxes (the motion), then polishes its end posture until both hold
/// (`pmp::polish`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseTolerance {
    /// The hand point within this of the goal's position (m).
    pub position_m: f64,
    /// The hand within this angle of the goal's orientation (rad).
    pub orientation_rad: f64,
}

impl Default for PoseTolerance {
    /// 1e-5 m and 1e-5 rad: TRAC-IK's default precision.
    fn default() -> Self {
        PoseTolerance {
            position_m: 1e-5,
            orientation_rad: 1e-5,
        }
    }
}

/// The tightest pose tolerance taken (m and rad). A coordinate of a metre holds about 2e-16 m in
/// f64 and forward kinematics through a dozen joints rounds to about 1e-15; a tolerance must
/// stand well above that to be checked at all.
pub const MIN_POSE_TOLERANCE: f64 = 1e-10;

impl PoseTolerance {
    /// The tolerance a user types: the position in mm and the orientation in degrees, each the
    /// default where not given. Not validated: [`PoseTolerance::validate`] (or
    /// [`Body::set_pose_tolerance`]) does that.
    pub fn mm_deg(position_mm: Option<f64>, orientation_deg: Option<f64>) -> PoseTolerance {
        let d = PoseTolerance::default();
        PoseTolerance {
            position_m: position_mm.map_or(d.position_m, |v| v * 1e-3),
            orientation_rad: orientation_deg.map_or(d.orientation_rad, f64::to_radians),
        }
    }

    /// Refuses a tolerance that is not finite, ≤ 0, finer than [`MIN_POSE_TOLERANCE`], over 1 m
    /// or over π rad.
    pub fn validate(&self) -> Result<()> {
        let check = |what: &str, v: f64, unit: &str, max: f64| {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Invalid(format!(
                    "pose tolerance: {what} = {v:e} {unit} must be a finite number > 0"
                )));
            }
            if v < MIN_POSE_TOLERANCE {
                return Err(Error::Invalid(format!(
                    "pose tolerance: {what} = {v:e} {unit} is finer than f64 arithmetic can \
                     check (at least {MIN_POSE_TOLERANCE:e} {unit})"
                )));
            }
            if v > max {
                return Err(Error::Invalid(format!(
                    "pose tolerance: {what} = {v:e} {unit} is over {max} {unit}"
                )));
            }
            Ok(())
        };
        check("position_m", self.position_m, "m", 1.0)?;
        check(
            "orientation_rad",
            self.orientation_rad,
            "rad",
            std::f64::consts::PI,
        )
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

/// One pose reach's outcome. Every error is measured at the returned posture: by forward
/// kinematics of the body model, and of the description. The verdict is reached when the body
/// model's hand is within the body's [`PoseTolerance`] in position and orientation.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseReach {
    /// The posture, and the hand point's position by the body model and by the description.
    pub reach: Reach,
    /// The orientation's error by the body model (rad).
    pub orientation_error_rad: f64,
    /// The orientation's error by the description (rad).
    pub true_orientation_error_rad: f64,
    /// Wall time of this goal's reach, restarts and polish included (s).
    pub time_s: f64,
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
    /// body built with [`BodyBuilder::pose_goals`](super::BodyBuilder::pose_goals). Each goal
    /// relaxes from the start posture (then from each restart while it is not reached), and its
    /// end posture is polished until the hand is within the body's [`PoseTolerance`].
    pub fn reach_pose(&self, goals: &[PoseGoal]) -> Result<Vec<PoseReach>> {
        self.reach_pose_from(goals, &self.start)
    }

    /// [`Body::reach_pose`] from `start`.
    pub fn reach_pose_from(&self, goals: &[PoseGoal], start: &[f64]) -> Result<Vec<PoseReach>> {
        self.reach_pose_tuned(goals, start, &super::Tuning::default())
    }
}

impl Body {
    /// The tolerance pose goals are reached to.
    pub fn pose_tolerance(&self) -> PoseTolerance {
        self.pose_tolerance
    }

    /// Sets the tolerance every later pose goal is reached to, once it validates.
    pub fn set_pose_tolerance(&mut self, t: PoseTolerance) -> Result<()> {
        t.validate()?;
        self.pose_tolerance = t;
        Ok(())
    }

    /// The posture pose reaches move toward within their null space (`None`: none).
    pub fn pose_rest(&self) -> Option<&[f64]> {
        self.pose_rest.as_deref()
    }

    /// Sets the rest posture (one value per joint, within the limits) that every later pose
    /// reach moves toward within its null space, once its hand is within the pose tolerance: a
    /// redundant arm's second objective. `None` turns it off: the polish then leaves the
    /// posture where its least-squares steps end.
    pub fn set_pose_rest(&mut self, rest: Option<&[f64]>) -> Result<()> {
        if let Some(r) = rest {
            self.twin
                .body
                .check_posture(r)
                .map_err(|e| Error::Invalid(format!("pose rest posture: {e}")))?;
        }
        self.pose_rest = rest.map(<[f64]>::to_vec);
        Ok(())
    }

    /// A polished batch result as a pose reach: its errors measured at its posture, its verdict
    /// `t`'s.
    pub(super) fn pose_reach_of(
        &self,
        goal: &PoseGoal,
        r: crate::pmp::batch::ReachResult,
        t: &PoseTolerance,
        ws: &mut (NetworkWorkspace, NetworkWorkspace),
    ) -> Result<PoseReach> {
        let (orientation_error_rad, true_orientation_error_rad) =
            self.orientation_errors(&goal.orientation, &r.q, ws)?;
        let bx = &ws.0.x;
        let position_error_mm = (0..3)
            .map(|k| (bx[k] - goal.position_m[k] * 1e3).powi(2))
            .sum::<f64>()
            .sqrt();
        let time_s = r.time_us * 1e-6;
        let mut reach = Reach::of(r, &ws.1.x[..3]);
        reach.sureness = self.sureness_at(&reach.q, &self.hands[..1], t.position_m * 1e3)?;
        reach.verdict = if position_error_mm <= t.position_m * 1e3
            && orientation_error_rad <= t.orientation_rad
        {
            Verdict::Reached
        } else {
            Verdict::OutOfReach {
                residual_mm: reach.residual_m * 1e3,
            }
        };
        Ok(PoseReach {
            reach,
            orientation_error_rad,
            true_orientation_error_rad,
            time_s,
        })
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
        let (axes, targets) = pose_targets(0, goal, &self.marker_frame()?)?;
        let net = &self.twin.body;
        let hand = self.hands[0].clone();
        let markers = orientation::marker_names(&hand);
        let named: Vec<(String, [f64; 3])> = std::iter::once(hand)
            .chain(axes.iter().map(|&a| markers[a].clone()))
            .zip(targets)
            .collect();
        let t0 = std::time::Instant::now();
        let (reach, mut tr) = self.record(&named, start, steps)?;
        // The motion ends where the polish puts its last posture.
        let fields = crate::pmp::Fields {
            attractors: named
                .iter()
                .map(|(p, t)| crate::pmp::Attractor::new(net, p, *t, Stiffness::Isotropic(1.0)))
                .collect::<Result<_>>()?,
            joint: JointField::default(),
        };
        let mut q = reach.q.clone();
        let mut polisher = crate::pmp::polish::Polisher::new(net);
        let p = polisher.polish(
            &fields,
            &mut q,
            &polish_within(&self.pose_tolerance, lever_mm),
        )?;
        let x = polisher.points();
        if let Some(last) = tr.len().checked_sub(1) {
            let (n, m) = (tr.dof, 3 * tr.n_points);
            tr.q[last * n..(last + 1) * n].copy_from_slice(&q);
            tr.x[last * m..(last + 1) * m].copy_from_slice(x);
        }
        let hand = 3 * net.point_index(&named[0].0)?;
        let r = crate::pmp::batch::ReachResult {
            reached: x[hand..hand + 3].to_vec(),
            residual_mm: p.worst_mm,
            verdict: reach.verdict,
            steps: reach.steps,
            restarts: kept.reach.restarts,
            start: None,
            time_us: t0.elapsed().as_secs_f64() * 1e6,
            q,
        };
        let mut ws = (net.workspace(), self.twin.truth.workspace());
        let t = self.pose_tolerance;
        Ok((self.pose_reach_of(goal, r, &t, &mut ws)?, Motion::of(tr)))
    }

    /// The point pose goals turn (its markers are the body's), or `None` for a body built
    /// without [`BodyBuilder::pose_goals`](super::BodyBuilder::pose_goals).
    pub fn pose_hand(&self) -> Option<&str> {
        self.marker_lever_mm.map(|_| self.hands[0].as_str())
    }

    /// A pose goal as the point goals it pulls: the hand to its position and each marker the
    /// orientation turns to where the orientation puts it, at the markers' lever. What
    /// [`Body::reach_pose`] relaxes toward; a caller that speaks point goals (the service)
    /// reaches them with [`Body::reach_points_tuned`] and judges the orientation with
    /// [`Body::pose_errors_rad`].
    pub fn pose_point_goals(&self, goal: &PoseGoal) -> Result<PointGoals> {
        let (axes, targets) = pose_targets(0, goal, &self.marker_frame()?)?;
        let hand = &self.hands[0];
        let markers = orientation::marker_names(hand);
        let points: Vec<&str> = std::iter::once(hand.as_str())
            .chain(axes.iter().map(|&a| markers[a].as_str()))
            .collect();
        PointGoals::mm(&points, vec![targets])
    }

    /// How far the hand at posture `q` is turned from `o` (rad): by the body model, and by the
    /// description. Needs a body built for pose goals.
    pub fn pose_errors_rad(&self, o: &Orientation, q: &[f64]) -> Result<(f64, f64)> {
        self.marker_lever_mm()?;
        let mut ws = (self.twin.body.workspace(), self.twin.truth.workspace());
        self.orientation_errors(o, q, &mut ws)
    }

    /// Where the body model holds its hand's markers; needs a body built for pose goals.
    pub(super) fn marker_frame(&self) -> Result<MarkerFrame> {
        self.marker_lever_mm()?;
        Ok(self.marker_frame.expect("built with the lever"))
    }

    pub(super) fn marker_lever_mm(&self) -> Result<f64> {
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

/// Where the relaxation hands a pose reach to the polish: its equilibrium ends once every pulled
/// point is within this (mm), or moves less than this in a substep. The polish converges in a
/// few steps from there, where the flow's last millimetre takes many substeps
/// (reports/pose-precision/).
pub const HANDOVER_MM: f64 = 1.0;

/// `relax` ending its equilibrium at the handover.
pub(super) fn handover(relax: &crate::pmp::RelaxParams) -> crate::pmp::RelaxParams {
    crate::pmp::RelaxParams {
        tolerance_mm: relax.tolerance_mm.max(HANDOVER_MM),
        ..relax.clone()
    }
}

/// The hand's and its pulled markers' targets (mm) for pose goal `i`, the markers held where
/// `frame` says, and which marker axes it pulls.
pub(super) fn pose_targets(
    i: usize,
    g: &PoseGoal,
    frame: &MarkerFrame,
) -> Result<(Vec<usize>, Vec<[f64; 3]>)> {
    let max_m = crate::pmp::field::MAX_TARGET_MM * 1e-3;
    if !g
        .position_m
        .iter()
        .all(|v| v.is_finite() && v.abs() <= max_m)
    {
        return Err(Error::Invalid(format!(
            "pose goal {i}: position {:?} m must be finite and within ±{max_m} m",
            g.position_m
        )));
    }
    let p = nalgebra::Vector3::from(g.position_m) * 1e3;
    let offsets = g.orientation.marker_offsets_in(frame);
    let mut t = vec![[p.x, p.y, p.z]];
    t.extend(
        offsets
            .iter()
            .map(|(_, d)| [p.x + d.x, p.y + d.y, p.z + d.z]),
    );
    Ok((offsets.iter().map(|(a, _)| *a).collect(), t))
}

/// The polish that puts the hand within `t`: every pulled point (the hand, and its markers
/// `lever_mm` from it) within a quarter of the position tolerance and of the markers' arc at the
/// orientation tolerance, so both hold with margin.
pub(super) fn polish_within(t: &PoseTolerance, lever_mm: f64) -> PolishParams {
    PolishParams {
        tolerance_mm: 0.25 * (t.position_m * 1e3).min(t.orientation_rad * lever_mm),
        ..PolishParams::default()
    }
}
