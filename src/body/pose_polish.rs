//! Pose goals reached as one call tunes them (a service request's duration, restarts, deadline
//! and pose tolerance), relaxed to the handover and polished as [`Body::reach_pose`] is.
//!
//! ```
//! use bodyschema::body::{Body, Orientation, PoseGoal, PoseTolerance, Tuning};
//!
//! let body = Body::builtin("staubli-tx90l").chain("arm").exact().pose_goals(0.1).build()?;
//! let goal = PoseGoal {
//!     position_m: [0.6, 0.1, 0.3],
//!     orientation: Orientation::pointing("z", [0.0, 0.0, -1.0])?,
//! };
//! // Within 0.1 mm and 1e-4 rad, this call only.
//! let t = Tuning {
//!     pose_tolerance: Some(PoseTolerance { position_m: 1e-4, orientation_rad: 1e-4 }),
//!     ..Tuning::default()
//! };
//! let r = &body.reach_pose_tuned(&[goal], body.start(), &t)?[0];
//! assert!(r.reach.reached() && r.orientation_error_rad <= 1e-4);
//! # Ok::<(), bodyschema::Error>(())
//! ```

use std::collections::BTreeMap;
use std::time::Instant;

use super::pose::{handover, polish_within, pose_targets};
use super::{Body, Motion, PoseGoal, PoseReach, Tuning};
use crate::error::Result;
use crate::pmp::batch::{BatchParams, Goal, ReachResult, reach_all_polished};
use crate::pmp::orientation::marker_names;
use crate::pmp::polish::Polisher;
use crate::pmp::{JointField, Relaxation, Stiffness, Trajectory};

impl Body {
    /// [`Body::reach_pose_from`] relaxing as `t` says (duration, steps, restarts, deadline) and
    /// polished until the hand is within `t.pose_tolerance` (the body's own unless given). The
    /// pose tolerance judges the reach: `t.tolerance_mm` is not used.
    pub fn reach_pose_tuned(
        &self,
        goals: &[PoseGoal],
        start: &[f64],
        t: &Tuning,
    ) -> Result<Vec<PoseReach>> {
        let (relax, restarts) = self.tuned(t)?;
        let tolerance = t.pose_tolerance.unwrap_or(self.pose_tolerance);
        let lever_mm = self.marker_lever_mm()?;
        let frame = self.marker_frame()?;
        let polish = polish_within(&tolerance, lever_mm);
        let net = &self.twin.body;
        let hand = &self.hands[0];
        let markers = marker_names(hand);
        // Goals pulling the same markers share one batch.
        let mut batches: BTreeMap<Vec<usize>, Vec<usize>> = BTreeMap::new();
        let mut targets = Vec::with_capacity(goals.len());
        for (i, g) in goals.iter().enumerate() {
            let (axes, t) = pose_targets(i, g, &frame)?;
            batches.entry(axes).or_default().push(i);
            targets.push(t);
        }
        let mut out: Vec<Option<PoseReach>> = vec![None; goals.len()];
        for (axes, members) in batches {
            let params = BatchParams {
                relax: handover(&relax),
                points: std::iter::once(hand.clone())
                    .chain(axes.iter().map(|&a| markers[a].clone()))
                    .collect(),
                stiffness: Stiffness::Isotropic(1.0),
                joint_field: JointField::default(),
                restarts: restarts.to_vec(),
            };
            let batch: Vec<Goal> = members
                .iter()
                .map(|&i| Goal {
                    targets: targets[i].clone(),
                })
                .collect();
            let rest = self.pose_rest.as_deref();
            let results = reach_all_polished(net, &batch, start, &params, &polish, rest)?;
            let mut ws = (net.workspace(), self.twin.truth.workspace());
            for (&i, r) in members.iter().zip(results) {
                out[i] = Some(self.pose_reach_of(&goals[i], r, &tolerance, &mut ws)?);
            }
        }
        // Every goal is in one batch.
        Ok(out.into_iter().flatten().collect())
    }

    /// Pose goal `goal` reached by one relaxation from `start`, tuned by `t` (its restarts
    /// unused: a restart would jump), recorded sample by sample, then polished as
    /// [`Body::reach_pose_tuned`] is. The motion's last sample is the polished posture, as in
    /// [`Body::pose_motion_from`].
    pub fn record_pose_tuned(
        &self,
        goal: &PoseGoal,
        start: &[f64],
        t: &Tuning,
    ) -> Result<(PoseReach, Motion)> {
        let (relax, _) = self.tuned(t)?;
        let tolerance = t.pose_tolerance.unwrap_or(self.pose_tolerance);
        let lever_mm = self.marker_lever_mm()?;
        let (axes, targets) = pose_targets(0, goal, &self.marker_frame()?)?;
        let net = &self.twin.body;
        let hand = &self.hands[0];
        let fields = self.pose_fields(&axes, &targets)?;
        let t0 = Instant::now();
        let mut tr = Trajectory::default();
        let mut relaxation = Relaxation::new(net);
        let s = relaxation.relax(&fields, start, &handover(&relax), Some(&mut tr))?;
        let mut q = relaxation.posture().to_vec();
        let mut polisher = Polisher::new(net);
        let p = polisher.polish(&fields, &mut q, &polish_within(&tolerance, lever_mm))?;
        let x = polisher.points();
        if let Some(last) = tr.len().checked_sub(1) {
            let (n, m) = (tr.dof, 3 * tr.n_points);
            tr.q[last * n..(last + 1) * n].copy_from_slice(&q);
            tr.x[last * m..(last + 1) * m].copy_from_slice(x);
        }
        let h = 3 * net.point_index(hand)?;
        let r = ReachResult {
            reached: x[h..h + 3].to_vec(),
            residual_mm: p.worst_mm,
            verdict: s.verdict,
            steps: s.steps,
            restarts: 0,
            start: None,
            time_us: t0.elapsed().as_secs_f64() * 1e6,
            q,
        };
        let mut ws = (net.workspace(), self.twin.truth.workspace());
        let reach = self.pose_reach_of(goal, r, &tolerance, &mut ws)?;
        Ok((reach, Motion::of(tr)))
    }
}
