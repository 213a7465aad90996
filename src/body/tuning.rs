//! [`Tuning`]: how one call relaxes where it differs from the body's own settings (a service's
//! request with its duration, tolerance, restarts and deadline), and the reaches that take it.
//!
//! ```
//! use bodyschema::body::{Body, PointGoals, Tuning};
//!
//! let body = Body::builtin("staubli-tx90l").build()?;
//! let goals = PointGoals::new(&["tcp"], &[vec![[0.6, 0.2, 0.5]]])?;
//! // Half a second, at most 2 imagined restarts, reached within 0.1 mm.
//! let tuning = Tuning {
//!     tau_s: Some(0.5),
//!     restarts: Some(2),
//!     tolerance_mm: Some(0.1),
//!     ..Tuning::default()
//! };
//! let r = &body.reach_points_tuned(&goals, body.start(), &tuning)?[0];
//! assert!(r.reached() && r.residual_m <= 0.1e-3 && r.restarts <= 2);
//! # Ok::<(), bodyschema::Error>(())
//! ```

use std::time::Instant;

use super::{Body, Motion, PointGoals, PointsReach, PoseTolerance};
use crate::error::{Error, Result};
use crate::pmp::{Attractor, Fields, JointField, RelaxParams, Relaxation, Stiffness, TimeBase};

/// How a reach relaxes, field by field where it differs from the body's own settings
/// ([`Body::relax_params`], [`Body::restart_postures`]); `None` keeps the body's.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tuning {
    /// The motion's duration (s), on a minimum-jerk time base.
    pub tau_s: Option<f64>,
    /// Integration steps over the motion.
    pub steps: Option<usize>,
    /// Reached when every pulled point is within this of its target in the body model (mm).
    pub tolerance_mm: Option<f64>,
    /// Equilibrium substeps after the motion.
    pub equilibrium_steps: Option<usize>,
    /// Tries only the first this many of the body's restart postures (at most all it holds).
    pub restarts: Option<usize>,
    /// Work past this instant is cut off with [`Error::DeadlinePassed`].
    pub deadline: Option<Instant>,
    /// How close a pose goal is reached ([`Body::reach_pose_tuned`]), in place of the body's
    /// [`Body::pose_tolerance`].
    pub pose_tolerance: Option<PoseTolerance>,
}

impl Body {
    /// The relaxation settings and restart postures a reach tuned by `t` uses, checked.
    pub(super) fn tuned(&self, t: &Tuning) -> Result<(RelaxParams, &[Vec<f64>])> {
        let mut p = self.relax.clone();
        if let Some(tau) = t.tau_s {
            p.time_base = TimeBase::minimum_jerk(tau)?;
        }
        if let Some(s) = t.steps {
            p.steps = s;
        }
        if let Some(tol) = t.tolerance_mm {
            p.reach_tolerance_mm = tol;
        }
        if let Some(e) = t.equilibrium_steps {
            p.equilibrium_steps = e;
        }
        if t.deadline.is_some() {
            p.deadline = t.deadline;
        }
        p.validate()?;
        if let Some(pose) = &t.pose_tolerance {
            pose.validate()?;
        }
        let restarts = match t.restarts {
            None => &self.restarts[..],
            Some(n) => self.restarts.get(..n).ok_or_else(|| {
                Error::Invalid(format!(
                    "{n} restarts: the body holds {} restart postures",
                    self.restarts.len()
                ))
            })?,
        };
        Ok((p, restarts))
    }

    /// Makes `t` the body's own settings: every later reach relaxes so, tries only the
    /// restarts it keeps, and reaches pose goals to its pose tolerance.
    pub fn tune(&mut self, t: &Tuning) -> Result<()> {
        let (relax, restarts) = self.tuned(t)?;
        let restarts = restarts.to_vec();
        self.relax = relax;
        self.restarts = restarts;
        if let Some(pose) = t.pose_tolerance {
            self.pose_tolerance = pose;
        }
        Ok(())
    }

    /// [`Body::reach_points_from`] relaxing as `t` says.
    pub fn reach_points_tuned(
        &self,
        goals: &PointGoals,
        start: &[f64],
        t: &Tuning,
    ) -> Result<Vec<PointsReach>> {
        let (relax, restarts) = self.tuned(t)?;
        self.reach_points_with(goals, start, &relax, restarts)
    }

    /// Goal `i` of `goals` reached by one relaxation from `start`, tuned by `t` (its restarts
    /// unused: a restart would jump), and recorded sample by sample: the motion a robot
    /// executes. Its last sample is the reach's posture.
    pub fn record_points_tuned(
        &self,
        goals: &PointGoals,
        i: usize,
        start: &[f64],
        t: &Tuning,
    ) -> Result<(PointsReach, Motion)> {
        let (relax, _) = self.tuned(t)?;
        let net = &self.twin.body;
        if i >= goals.len() {
            return Err(Error::Invalid(format!(
                "goal {i}: there are {} goals",
                goals.len()
            )));
        }
        let row = goals.targets_mm(i);
        let fields = Fields {
            attractors: goals
                .points()
                .iter()
                .zip(row)
                .map(|(p, t)| Attractor::new(net, p, *t, Stiffness::Isotropic(1.0)))
                .collect::<Result<_>>()?,
            joint: JointField::default(),
        };
        let t0 = Instant::now();
        let mut trajectory = crate::pmp::Trajectory::default();
        let mut r = Relaxation::new(net);
        let s = r.relax(&fields, start, &relax, Some(&mut trajectory))?;
        let q = r.posture().to_vec();
        let x = r.points();
        let m = |k: usize| [x[3 * k], x[3 * k + 1], x[3 * k + 2]].map(|v| v * 1e-3);
        let points_m = goals
            .points()
            .iter()
            .map(|p| net.point_index(p).map(m))
            .collect::<Result<_>>()?;
        let idx = self.point_indices(goals.points())?;
        let mut tws = self.twin.truth.workspace();
        self.twin.truth.positions(&mut tws, &q)?;
        let reach = PointsReach {
            sureness: self.sureness_at(&q, goals.points(), relax.reach_tolerance_mm)?,
            points_m,
            true_points_m: idx
                .iter()
                .map(|&k| [tws.x[3 * k], tws.x[3 * k + 1], tws.x[3 * k + 2]].map(|v| v * 1e-3))
                .collect(),
            residual_m: s.residual_mm * 1e-3,
            verdict: s.verdict,
            restarts: 0,
            steps: s.steps,
            start: None,
            time_s: t0.elapsed().as_secs_f64(),
            q,
        };
        Ok((reach, Motion::of(trajectory)))
    }
}
