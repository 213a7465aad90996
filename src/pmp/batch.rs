//! Many independent reaches at once, spread over the cores (rayon); each worker reuses one
//! [`Relaxation`], so a reach allocates only its result.

use rayon::prelude::*;

use super::field::{Attractor, Fields, JointField, Stiffness};
use super::network::PmpNetwork;
use super::relax::{RelaxParams, Relaxation, Verdict};
use crate::error::Result;

/// One goal set of a batch: a target per named point (mm).
#[derive(Debug, Clone, PartialEq)]
pub struct Goal {
    /// The targets (mm, root frame), one per point of [`BatchParams::points`], in that order.
    pub targets: Vec<[f64; 3]>,
}

/// How a batch reaches.
#[derive(Debug, Clone)]
pub struct BatchParams {
    /// The relaxation settings of every reach: time base, steps, tolerances.
    pub relax: RelaxParams,
    /// Points the goals' targets are for, in order.
    pub points: Vec<String>,
    /// The stiffness of every goal's attractors.
    pub stiffness: Stiffness,
    /// The joint-space field (limit repulsion, rest posture) acting in every reach.
    pub joint_field: JointField,
    /// Imagined restarts tried, in order, while a goal is not reached.
    pub restarts: Vec<Vec<f64>>,
}

/// The outcome of one reach.
#[derive(Debug, Clone, PartialEq)]
pub struct ReachResult {
    /// The final posture (one value per network joint, rad), that of the best start tried.
    pub q: Vec<f64>,
    /// The goal points' final positions in the body model (mm), three per point.
    pub reached: Vec<f64>,
    /// The largest judged goal residual |x_T − x| in the body model (mm).
    pub residual_mm: f64,
    /// Whether the goal was reached, or the body's best equilibrium short of it.
    pub verdict: Verdict,
    /// Integration steps of the kept relaxation (motion plus equilibrium substeps).
    pub steps: usize,
    /// Imagined restarts run after the relaxation from `q0` (0: none was needed).
    pub restarts: usize,
    /// The restart (index into the batch's restarts) whose posture was kept; `None`: the start.
    pub start: Option<usize>,
    /// Wall time of this reach, restarts included (µs).
    pub time_us: f64,
}

/// Reaches every goal from `q0`, in parallel.
pub fn reach_all(
    net: &PmpNetwork,
    goals: &[Goal],
    q0: &[f64],
    params: &BatchParams,
) -> Result<Vec<ReachResult>> {
    params.relax.validate()?;
    params.joint_field.validate(net)?;
    net.check_posture(q0)?;
    for r in &params.restarts {
        net.check_posture(r)?;
    }
    let point_idx: Vec<usize> = params
        .points
        .iter()
        .map(|p| net.point_index(p))
        .collect::<Result<_>>()?;
    goals
        .par_iter()
        .map_init(
            || (Relaxation::new(net), Vec::new()),
            |(relax, best), goal| reach_one(relax, best, net, goal, q0, params, &point_idx),
        )
        .collect()
}

fn reach_one(
    relax: &mut Relaxation,
    best: &mut Vec<f64>,
    net: &PmpNetwork,
    goal: &Goal,
    q0: &[f64],
    params: &BatchParams,
    point_idx: &[usize],
) -> Result<ReachResult> {
    let attractors = params
        .points
        .iter()
        .zip(&goal.targets)
        .map(|(p, t)| Attractor::new(net, p, *t, params.stiffness))
        .collect::<Result<Vec<_>>>()?;
    let fields = Fields {
        attractors,
        joint: params.joint_field.clone(),
    };
    let start = std::time::Instant::now();
    let (s, used, winner) =
        relax.relax_with_restarts(&fields, q0, &params.relax, &params.restarts, best)?;
    let time_us = start.elapsed().as_secs_f64() * 1e6;
    let x = relax.points();
    let reached = point_idx
        .iter()
        .flat_map(|&p| x[3 * p..3 * p + 3].iter().copied())
        .collect();
    Ok(ReachResult {
        q: relax.posture().to_vec(),
        reached,
        residual_mm: s.residual_mm,
        verdict: s.verdict,
        steps: s.steps,
        restarts: used,
        start: winner,
        time_us,
    })
}
