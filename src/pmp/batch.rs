//! Many independent reaches at once, spread over the cores (rayon); each worker reuses one
//! [`Relaxation`] (and one [`Polisher`]), so a reach allocates only its result.

use rayon::prelude::*;

use super::field::{Attractor, Fields, JointField, Stiffness};
use super::network::PmpNetwork;
use super::polish::{NullSpaceParams, PolishParams, Polisher};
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
    let point_idx = checked_points(net, q0, params)?;
    goals
        .par_iter()
        .map_init(
            || (Relaxation::new(net), Vec::new()),
            |(relax, best), goal| reach_one(relax, best, net, goal, q0, params, &point_idx),
        )
        .collect()
}

/// Checks the joint field, the start and the restarts against `net`; the pulled points' indices.
fn checked_points(net: &PmpNetwork, q0: &[f64], params: &BatchParams) -> Result<Vec<usize>> {
    params.joint_field.validate(net)?;
    net.check_posture(q0)?;
    for r in &params.restarts {
        net.check_posture(r)?;
    }
    params.points.iter().map(|p| net.point_index(p)).collect()
}

fn fields_of(net: &PmpNetwork, goal: &Goal, params: &BatchParams) -> Result<Fields> {
    let attractors = params
        .points
        .iter()
        .zip(&goal.targets)
        .map(|(p, t)| Attractor::new(net, p, *t, params.stiffness))
        .collect::<Result<Vec<_>>>()?;
    Ok(Fields {
        attractors,
        joint: params.joint_field.clone(),
    })
}

/// [`reach_all`] with each relaxation's end polished ([`Polisher`]): from `q0`, then from each
/// restart in turn until a polished posture has every point within `polish`'s tolerance. The
/// verdict is that tolerance's; the posture kept is the best polished one. With a `rest`
/// posture, a polished posture then moves toward it within the null space
/// ([`Polisher::rest_in_null_space`]).
pub fn reach_all_polished(
    net: &PmpNetwork,
    goals: &[Goal],
    q0: &[f64],
    params: &BatchParams,
    polish: &PolishParams,
    rest: Option<&[f64]>,
) -> Result<Vec<ReachResult>> {
    params.relax.validate()?;
    polish.validate()?;
    let point_idx = checked_points(net, q0, params)?;
    if let Some(r) = rest {
        net.check_posture(r)?;
    }
    goals
        .par_iter()
        .map_init(
            || Scratch {
                relax: Relaxation::new(net),
                polisher: Polisher::new(net),
                q: Vec::new(),
                best_q: Vec::new(),
                best_x: Vec::new(),
            },
            |s, goal| polished_one(s, net, goal, q0, (params, polish, rest), &point_idx),
        )
        .collect()
}

/// One worker's reusable state for polished reaches.
struct Scratch<'n> {
    relax: Relaxation<'n>,
    polisher: Polisher<'n>,
    q: Vec<f64>,
    best_q: Vec<f64>,
    best_x: Vec<f64>,
}

fn polished_one(
    s: &mut Scratch,
    net: &PmpNetwork,
    goal: &Goal,
    q0: &[f64],
    (params, polish, rest): (&BatchParams, &PolishParams, Option<&[f64]>),
    point_idx: &[usize],
) -> Result<ReachResult> {
    let fields = fields_of(net, goal, params)?;
    let t0 = std::time::Instant::now();
    let mut best = (f64::INFINITY, 0, None);
    let mut used = 0;
    for k in 0..=params.restarts.len() {
        if k > 0 {
            if best.0 <= polish.tolerance_mm {
                break;
            }
            if params
                .relax
                .deadline
                .is_some_and(|d| std::time::Instant::now() >= d)
            {
                return Err(crate::error::Error::DeadlinePassed);
            }
            used = k;
        }
        // A restart's start keeps the frozen joints where `q0` holds them.
        s.q.clear();
        s.q.extend(q0.iter().enumerate().map(|(j, v)| match k {
            0 => *v,
            _ if net.admittance[j] == 0.0 => *v,
            _ => params.restarts[k - 1][j],
        }));
        let r = s.relax.relax(&fields, &s.q, &params.relax, None)?;
        s.q.copy_from_slice(s.relax.posture());
        let mut p = s.polisher.polish(&fields, &mut s.q, polish)?;
        if let Some(rest) = rest
            && p.worst_mm <= polish.tolerance_mm
        {
            p = s.polisher.rest_in_null_space(
                &fields,
                &mut s.q,
                rest,
                polish,
                &NullSpaceParams::default(),
            )?;
        }
        if p.worst_mm < best.0 {
            best = (p.worst_mm, r.steps, (k > 0).then(|| k - 1));
            s.best_q.clone_from(&s.q);
            let x = s.polisher.points();
            s.best_x.clear();
            s.best_x.extend(
                point_idx
                    .iter()
                    .flat_map(|&p| x[3 * p..3 * p + 3].iter().copied()),
            );
        }
    }
    let (worst, steps, start) = best;
    Ok(ReachResult {
        q: s.best_q.clone(),
        reached: s.best_x.clone(),
        residual_mm: worst,
        verdict: if worst <= polish.tolerance_mm {
            Verdict::Reached
        } else {
            Verdict::OutOfReach { residual_mm: worst }
        },
        steps,
        restarts: used,
        start,
        time_us: t0.elapsed().as_secs_f64() * 1e6,
    })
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
    let fields = fields_of(net, goal, params)?;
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
