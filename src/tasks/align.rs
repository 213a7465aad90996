//! The perception–action–proprioception loop (SPEC §6, the paper's Fig. 8): align a fuse held
//! in the hand over a hole from seen positions. Each loop looks at both, and moves the hand to
//!
//!   new goal = hand (forward model) + (seen hole + approach − seen fuse),
//!
//! relaxing the body schema from where it is, until the seen distance is under the tolerance.
//! The shared bias of the two seen positions cancels in the difference, and the schema's own
//! error cancels because the fuse is seen where the hand really is.
//!
//! A single look leaves the alignment as noisy as the difference of two noisy positions (√2·σ
//! per axis). The loop therefore pools its looks: the hole does not move, and the fuse's offset
//! from the forward-model hand is constant while the hand stays near one place (a rigid grasp),
//! so both are averaged over the looks taken since the hand last moved far. It stops when the
//! pooled seen distance plus its uncertainty (the `confidence` radius of the pooled noise) is
//! under the tolerance. `pool: false` gives the plain loop for comparison.

use nalgebra::{Isometry3, Point3};

use super::geometry::{P3, dist};
use super::perception::Eye;
use crate::error::{Error, Result};
use crate::kinematics::{Chain, ChainWorkspace};
use crate::pmp::network::NetworkWorkspace;
use crate::pmp::{Attractor, Fields, JointField, PmpNetwork, RelaxParams, Relaxation, Stiffness};

/// How the loop runs.
#[derive(Debug, Clone, PartialEq)]
pub struct AlignParams {
    /// Done when the seen distance is under this (mm).
    pub tolerance_mm: f64,
    /// Pool the looks (see the module's notes); false: the plain loop on single looks.
    pub pool: bool,
    /// With pooling: the probability that the true distance is under the tolerance when the
    /// loop stops, given the noise level.
    pub confidence: f64,
    /// The loop stops this much inside the tolerance (mm): room for what the looks cannot
    /// average away (the bias gradient over the approach offset, the last motion's error).
    pub margin_mm: f64,
    /// A hand motion longer than this, or than 3√2 noise deviations if more (mm; a move driven
    /// by noisy looks jumps that far), starts a new pool of fuse looks.
    pub pool_reset_mm: f64,
    /// With pooling, the loop also keeps correcting a pooled error larger than its uncertainty,
    /// down to this (mm): with little noise it does not stop just inside the tolerance.
    pub correct_below_mm: f64,
    /// At most this many loops in a trial.
    pub max_loops: usize,
    /// Where the fuse should be relative to the hole (mm): above it, ready to insert.
    pub approach_mm: P3,
    /// The relaxation each loop's move runs with.
    pub relax: RelaxParams,
}

impl Default for AlignParams {
    fn default() -> Self {
        AlignParams {
            tolerance_mm: 5.0,
            pool: true,
            confidence: 0.99,
            margin_mm: 1.0,
            pool_reset_mm: 10.0,
            correct_below_mm: 1.0,
            max_loops: 30,
            approach_mm: [0.0, 0.0, 30.0],
            relax: RelaxParams::default(),
        }
    }
}

/// The radius holding `p` of a 3-D isotropic Gaussian with unit deviation (the χ₃ quantile),
/// by bisection on the χ₃ distribution function. Used for the pooled distance's confidence radius.
///
/// ```
/// let r = bodyschema::tasks::align::chi3_quantile(0.95);
/// assert!((r - 2.7955).abs() < 1e-3);
/// ```
pub fn chi3_quantile(p: f64) -> f64 {
    let cdf = |r: f64| {
        libm_erf(r / std::f64::consts::SQRT_2)
            - (2.0 / std::f64::consts::PI).sqrt() * r * (-0.5 * r * r).exp()
    };
    let (mut lo, mut hi) = (0.0, 10.0);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if cdf(mid) < p { lo = mid } else { hi = mid }
    }
    0.5 * (lo + hi)
}

/// erf by Abramowitz–Stegun 7.1.26 (|error| < 1.5e-7): enough for a quantile.
fn libm_erf(x: f64) -> f64 {
    let s = x.signum();
    let x = x.abs();
    let t = 1.0 / (1.0 + 0.3275911 * x);
    let y = 1.0
        - (((((1.061405429 * t - 1.453152027) * t) + 1.421413741) * t - 0.284496736) * t
            + 0.254829592)
            * t
            * (-x * x).exp();
    s * y
}

/// One loop of a trial.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopRecord {
    /// The loop's looks: the fuse and the hole, as seen (mm).
    pub seen_fuse: P3,
    /// The hole as seen in the same look (mm).
    pub seen_hole: P3,
    /// The true fuse position when the looks were taken (mm).
    pub true_fuse: P3,
    /// Single-look seen distance |seen hole + approach − seen fuse| (mm).
    pub seen_distance_mm: f64,
    /// Pooled seen distance and its confidence radius (mm).
    pub pooled_distance_mm: f64,
    /// The confidence radius of the pooled distance (mm).
    pub uncertainty_mm: f64,
    /// True distance of the fuse from where it should be (mm).
    pub true_distance_mm: f64,
}

/// A trial's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct AlignOutcome {
    /// The loops run, in order.
    pub loops: Vec<LoopRecord>,
    /// The loop stopped on its criterion (not on `max_loops`).
    pub converged: bool,
    /// True final distance of the fuse from where it should be (mm).
    pub true_error_mm: f64,
    /// The final posture.
    pub q: Vec<f64>,
    /// The posture at the start and after each loop's move.
    pub postures: Vec<Vec<f64>>,
}

impl AlignOutcome {
    /// Each look at the hand's point with the posture it was taken at (what the eye saw of the
    /// hand itself when the loop's grasp offset is zero).
    pub fn sightings(&self) -> Vec<(Vec<f64>, P3)> {
        self.postures
            .iter()
            .zip(&self.loops)
            .map(|(q, l)| (q.clone(), l.seen_fuse))
            .collect()
    }
}

/// What a trial works with: the learnt body and the exact hand chain that gives the true pose of
/// the hand's point (the palm, a tool centre point), with the same joints.
pub struct AlignRig<'a> {
    /// The learnt body; it has the hand's point, and the upright point if there is one.
    pub body: &'a PmpNetwork,
    /// Exact chain with the hand's frame as its only point.
    pub hand: &'a Chain,
    /// The fuse's position in the hand's frame (mm): where the grasp holds it.
    pub grasp_mm: P3,
    /// Keep the hand upright while it moves: a second attractor holds this point straight above
    /// the hand's goal (an industrial gripper pointing down).
    pub upright: Option<Upright>,
}

/// A point held a fixed height above the hand's goal (a wrist above the tool tip): the second
/// attractor that sets the approach direction. It shapes and is not judged (see
/// [`Attractor::judged`]); its stiffness, small beside the hand's 1, makes the hand's goal win
/// where a learnt body's wrist–tip distance is a little off.
#[derive(Debug, Clone, PartialEq)]
pub struct Upright {
    /// The body point held above the hand's goal (a wrist).
    pub point: String,
    /// How far above the hand's goal it is held (mm).
    pub height_mm: f64,
    /// The stiffness of its attractor (the hand's is 1).
    pub stiffness: f64,
}

impl Upright {
    /// The attractors that bring `hand` to `goal` upright: the hand's, then this point's.
    pub fn attractors(
        up: Option<&Upright>,
        body: &PmpNetwork,
        hand: &str,
        goal: P3,
    ) -> Result<Vec<Attractor>> {
        let mut v = vec![Attractor::new(body, hand, goal, Stiffness::Isotropic(1.0))?];
        if let Some(u) = up {
            v.push(
                Attractor::new(
                    body,
                    &u.point,
                    [goal[0], goal[1], goal[2] + u.height_mm],
                    Stiffness::Isotropic(u.stiffness),
                )?
                .shaping(),
            );
        }
        Ok(v)
    }
}

struct Scratch<'a> {
    relax: Relaxation<'a>,
    ws: NetworkWorkspace,
    cws: ChainWorkspace,
    pose: [Isometry3<f64>; 1],
    qc: Vec<f64>,
    index: Vec<usize>,
}

impl AlignRig<'_> {
    /// The body's joint for each of the hand chain's, and the body's index of the hand's point.
    fn check(&self) -> Result<(Vec<usize>, usize)> {
        if self.hand.n_points() != 1 {
            return Err(Error::Invalid(
                "alignment: the hand chain must have one point (the palm or tool centre)".into(),
            ));
        }
        let name = self.hand.point_names().next().unwrap_or_default();
        let point = self.body.point_index(name)?;
        if let Some(u) = &self.upright {
            self.body.point_index(&u.point)?;
        }
        let index = self
            .hand
            .joint_names()
            .map(|j| self.body.joint_index(j))
            .collect::<Result<_>>()?;
        Ok((index, point))
    }

    /// The fuse's true position at posture `q` (mm).
    fn true_fuse(&self, s: &mut Scratch, q: &[f64]) -> Result<P3> {
        for (k, &i) in s.index.iter().enumerate() {
            s.qc[k] = q[i];
        }
        self.hand.poses(&mut s.cws, &s.qc, &mut s.pose)?;
        let g = Point3::new(
            self.grasp_mm[0] * 1e-3,
            self.grasp_mm[1] * 1e-3,
            self.grasp_mm[2] * 1e-3,
        );
        let p = s.pose[0] * g;
        Ok([p.x * 1e3, p.y * 1e3, p.z * 1e3])
    }

    /// The grasp that holds the fuse `below_mm` under the palm (root frame) at posture `q`.
    pub fn grasp_below(hand: &Chain, body: &PmpNetwork, q: &[f64], below_mm: f64) -> Result<P3> {
        let qc: Vec<f64> = hand
            .joint_names()
            .map(|j| body.joint_index(j).map(|i| q[i]))
            .collect::<Result<_>>()?;
        let mut ws = hand.workspace();
        let mut pose = [Isometry3::identity()];
        hand.poses(&mut ws, &qc, &mut pose)?;
        let local = pose[0]
            .rotation
            .inverse_transform_vector(&nalgebra::Vector3::new(0.0, 0.0, -below_mm));
        Ok([local.x, local.y, local.z])
    }

    /// Runs the loop from posture `q0` toward the hole truly at `hole` (mm), seen by `eye`.
    pub fn align(
        &self,
        q0: &[f64],
        hole: P3,
        eye: &mut Eye,
        noise_mm: f64,
        params: &AlignParams,
    ) -> Result<AlignOutcome> {
        let (index, hand_point) = self.check()?;
        self.body.check_posture(q0)?;
        let mut s = Scratch {
            relax: Relaxation::new(self.body),
            ws: self.body.workspace(),
            cws: self.hand.workspace(),
            pose: [Isometry3::identity()],
            qc: vec![0.0; index.len()],
            index,
        };
        let radius = chi3_quantile(params.confidence);
        let reset_mm = params
            .pool_reset_mm
            .max(3.0 * std::f64::consts::SQRT_2 * noise_mm);
        let ap = params.approach_mm;
        let want = [hole[0] + ap[0], hole[1] + ap[1], hole[2] + ap[2]];
        let mut q = q0.to_vec();
        let mut postures = vec![q.clone()];
        let mut loops = Vec::new();
        let (mut hole_sum, mut n_hole) = ([0.0; 3], 0usize);
        let (mut off_sum, mut n_off) = ([0.0; 3], 0usize);
        let mut pool_origin: Option<P3> = None;
        let mut converged = false;
        let point = self.body.points[hand_point].clone();
        for _ in 0..params.max_loops {
            self.body.positions(&mut s.ws, &q)?;
            let x = &s.ws.x[3 * hand_point..3 * hand_point + 3];
            let hand = [x[0], x[1], x[2]];
            let true_fuse = self.true_fuse(&mut s, &q)?;
            let seen_fuse = eye.see(true_fuse);
            let seen_hole = eye.see(hole);
            // Pool the looks while the hand stays near where the pool began.
            if !params.pool || pool_origin.is_none_or(|o| dist(o, hand) > reset_mm) {
                off_sum = [0.0; 3];
                n_off = 0;
                pool_origin = Some(hand);
            }
            if !params.pool {
                hole_sum = [0.0; 3];
                n_hole = 0;
            }
            for k in 0..3 {
                hole_sum[k] += seen_hole[k];
                off_sum[k] += seen_fuse[k] - hand[k];
            }
            n_hole += 1;
            n_off += 1;
            let est_hole = hole_sum.map(|v| v / n_hole as f64);
            let est_fuse = [0, 1, 2].map(|k| hand[k] + off_sum[k] / n_off as f64);
            let d = [0, 1, 2].map(|k| est_hole[k] + ap[k] - est_fuse[k]);
            let pooled = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let single = dist(
                [
                    seen_hole[0] + ap[0],
                    seen_hole[1] + ap[1],
                    seen_hole[2] + ap[2],
                ],
                seen_fuse,
            );
            let uncertainty = if params.pool {
                radius * noise_mm * (1.0 / n_hole as f64 + 1.0 / n_off as f64).sqrt()
            } else {
                0.0
            };
            loops.push(LoopRecord {
                seen_fuse,
                seen_hole,
                true_fuse,
                seen_distance_mm: single,
                pooled_distance_mm: pooled,
                uncertainty_mm: uncertainty,
                true_distance_mm: dist(true_fuse, want),
            });
            let settled = !params.pool || pooled <= uncertainty || pooled < params.correct_below_mm;
            if pooled + uncertainty < params.tolerance_mm - params.margin_mm && settled {
                converged = true;
                break;
            }
            // Move the hand by the seen difference, relaxing the schema from where it is.
            let goal = [hand[0] + d[0], hand[1] + d[1], hand[2] + d[2]];
            let fields = Fields {
                attractors: Upright::attractors(self.upright.as_ref(), self.body, &point, goal)?,
                joint: JointField::default(),
            };
            // Out of reach, the body goes as far as it can; the next look tells how far that is.
            s.relax.relax(&fields, &q, &params.relax, None)?;
            q.copy_from_slice(s.relax.posture());
            postures.push(q.clone());
        }
        let true_fuse = self.true_fuse(&mut s, &q)?;
        Ok(AlignOutcome {
            converged,
            true_error_mm: dist(true_fuse, want),
            loops,
            q,
            postures,
        })
    }
}
