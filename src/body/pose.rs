//! Pose goals: the hand's position and orientation, pulled through markers on its frame.

use super::{Body, Motion, PointGoals, Reach};
use crate::error::{Error, Result};
use crate::pmp::batch::{BatchParams, Goal, reach_all};
use crate::pmp::network::NetworkWorkspace;
use crate::pmp::orientation::{self, Orientation};
use crate::pmp::{JointField, Stiffness};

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
    /// body built with [`BodyBuilder::pose_goals`](super::BodyBuilder::pose_goals). A goal is
    /// reached when the hand point and every marker it pulls are within the reach tolerance.
    pub fn reach_pose(&self, goals: &[PoseGoal]) -> Result<Vec<PoseReach>> {
        self.reach_pose_from(goals, &self.start)
    }

    /// [`Body::reach_pose`] from `start`.
    pub fn reach_pose_from(&self, goals: &[PoseGoal], start: &[f64]) -> Result<Vec<PoseReach>> {
        let lever_mm = self.marker_lever_mm()?;
        let net = &self.twin.body;
        let hand = self.hands[0].clone();
        let markers = orientation::marker_names(&hand);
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
                    reach: Reach::of(r, &tws.x[..3]),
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
        let hand = self.hands[0].clone();
        let markers = orientation::marker_names(&hand);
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
        let lever_mm = self.marker_lever_mm()?;
        let (axes, targets) = pose_targets(0, goal, lever_mm)?;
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
    let offsets = g.orientation.marker_offsets(lever_mm);
    let mut t = vec![[p.x, p.y, p.z]];
    t.extend(
        offsets
            .iter()
            .map(|(_, d)| [p.x + d.x, p.y + d.y, p.z + d.z]),
    );
    Ok((offsets.iter().map(|(a, _)| *a).collect(), t))
}
