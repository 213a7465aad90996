//! Recorded motions and imagination: a reach with its motion in SI units, and whether the
//! target lies where the body model is trusted.

use super::{Body, Reach};
use crate::error::{Error, Result};
use crate::pmp::{Attractor, Fields, JointField, RelaxParams, Relaxation, Stiffness, Trajectory};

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
    pub(super) fn of(tr: Trajectory) -> Motion {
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

    /// The first point's trusted box (mm).
    fn trusted_box_mm(&self) -> Option<crate::schema::eval::Box6> {
        self.trusted.first().copied().flatten()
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
        let hand = self.hands[0].clone();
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
    pub(super) fn joint_motion(&self, q0: &[f64], q1: &[f64], steps: usize) -> Result<Motion> {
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
    pub(super) fn motion_steps(&self, rate_hz: f64) -> Result<usize> {
        let tau = self.relax.time_base.duration();
        let samples = (tau * rate_hz).ceil();
        if !(rate_hz.is_finite() && rate_hz > 0.0) || samples >= MAX_MOTION_SAMPLES as f64 {
            return Err(Error::Invalid(format!(
                "motion rate {} Hz over {tau} s: give a rate > 0 that makes fewer than \
                 {MAX_MOTION_SAMPLES} samples",
                crate::io::shown(rate_hz)
            )));
        }
        Ok((samples as usize).max(4))
    }

    /// One relaxation from `q0` toward `targets` (point, mm) in `steps` motion steps, recorded.
    /// The reach's first point is the first target's.
    pub(super) fn record(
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
            sureness: self.sureness_at(&q, &[targets[0].0.clone()], params.reach_tolerance_mm)?,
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
