//! Two TX90L arms in one workspace (Fig. 11): random pairs of goals reached at once,
//! imagination's predicted collisions through a links schema, and re-planning by waiting.

use std::sync::Arc;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::Progress;
use crate::babble::{BabbleParams, babble};
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model, builtin};
use crate::pmp::preset::Knowledge;
use crate::schema::Schema;
use crate::tasks::geometry::P3;
use crate::tasks::two_robots::{self, Motion, PairOutcome, Robot};

/// The two-robot figures (Fig. 11).
#[derive(Debug, Clone, serde::Serialize)]
pub struct TwoRobotSummary {
    /// Pairs of random goals run.
    pub pairs: usize,
    /// Imagined closest approaches under this predict a collision: twice
    /// `calibration_max_mm` (mm).
    pub safety_mm: f64,
    /// RMSE of the links schema over its points on 20,000 fresh postures of its training
    /// ranges (mm).
    pub link_rmse_mm: f64,
    /// Largest error of the links schema over its points on those postures (mm).
    pub link_max_mm: f64,
    /// Largest link error along the calibration motions (mm).
    pub calibration_max_mm: f64,
    /// Pairs whose links overlap on the true bodies when both arms run at once.
    pub executed_collisions: usize,
    /// Pairs whose imagined closest approach fell under the safety margin.
    pub predicted_collisions: usize,
    /// Pairs that collide run at once but were not predicted to.
    pub false_negatives: usize,
    /// Pairs predicted to collide that do not collide run at once.
    pub false_positives: usize,
    /// False positives as a share of the predicted collisions, 0–1.
    pub false_positive_rate: f64,
    /// Pairs whose kept plan still collides on the true bodies.
    pub collisions_after_replanning: usize,
    /// Each plan kept (by its label) and how many pairs kept it.
    pub plans: Vec<(String, usize)>,
}

/// The motions' time constant (s), relaxation steps and the check's time step (s).
pub const TAU_S: f64 = 1.0;
/// Relaxation steps of each imagined motion.
pub const STEPS: usize = 50;
/// Time step of the anticipated links' check (s).
pub const DT_S: f64 = 0.01;
/// Imagined calibration motions the safety margin is taken over.
pub const CALIBRATION: usize = 200;

/// Points of a plot: (x, y), e.g. a TCP path from above (mm) or a distance over time (s, mm).
pub type Points = Vec<(f64, f64)>;

/// Fig. 11: the first pair that would collide run at once.
pub struct Fig11 {
    /// The pair's outcome (its kept plan and motions).
    pub outcome: PairOutcome,
    /// The two arms' imagined motions run together.
    pub imagined: (Motion, Motion),
    /// Their TCP paths, top view (mm).
    pub tcp_paths: (Points, Points),
    /// Where A's TCP is at the predicted collision, top view (mm).
    pub hit: (f64, f64),
    /// Closest link distance over time: together imagined, together executed, re-planned
    /// executed (s, mm).
    pub clearance: [Points; 3],
}

/// The two-robot experiment.
pub struct TwoRobots {
    /// The figures.
    pub summary: TwoRobotSummary,
    /// Each pair's goals (A's, B's; mm) and outcome.
    pub outcomes: Vec<(P3, P3, PairOutcome)>,
    /// The TX90L's model.
    pub model: Arc<Model>,
    /// The two arms.
    pub robots: (Robot, Robot),
    /// Fig. 11, when a pair would collide.
    pub fig11: Option<Fig11>,
}

/// A motion frozen at time `t`: its posture then, held.
fn frozen(m: &Motion, t: f64) -> Motion {
    let mut c = m.clone();
    let mut q = vec![0.0; m.q[0].len()];
    m.at(t, &mut q);
    c.q = vec![q];
    c.delay_s = 0.0;
    c
}

/// The closest link distance of `x` on A and `y` on B every 20 ms (imagined or true bodies).
fn clearance_series(
    a: &Robot,
    b: &Robot,
    x: &Motion,
    y: &Motion,
    imagined: bool,
) -> Vec<(f64, f64)> {
    let end = x.end_s().max(y.end_s());
    (0..=((end / 0.02).ceil() as usize))
        .map(|i| {
            let t = (i as f64 * 0.02).min(end);
            let d = two_robots::closest_approach(a, &frozen(x, t), b, &frozen(y, t), imagined, 1.0)
                .map(|v| v.0)
                .unwrap_or(f64::NAN);
            (t, d)
        })
        .collect()
}

fn tcp_path(rob: &Robot, m: &Motion) -> Result<Vec<(f64, f64)>> {
    let mut ws = rob.twin.body.workspace();
    m.q.iter()
        .map(|q| {
            let l = rob.links(q, true, &mut ws)?;
            Ok((l[3].1[0], l[3].1[1]))
        })
        .collect()
}

fn fig11(a: &Robot, b: &Robot, ga: P3, gb: P3, o: &PairOutcome) -> Result<Fig11> {
    let (ma, _) = a.imagine(&a.start, ga, TAU_S, STEPS)?;
    let (mb, _) = b.imagine(&b.start, gb, TAU_S, STEPS)?;
    let mut ws = a.twin.body.workspace();
    let mut q = vec![0.0; a.start.len()];
    ma.at(o.predicted_t_s, &mut q);
    let hit = a.links(&q, true, &mut ws)?[3].1;
    Ok(Fig11 {
        tcp_paths: (tcp_path(a, &ma)?, tcp_path(b, &mb)?),
        hit: (hit[0], hit[1]),
        clearance: [
            clearance_series(a, b, &ma, &mb, true),
            clearance_series(a, b, &ma, &mb, false),
            clearance_series(a, b, &o.motions.0, &o.motions.1, false),
        ],
        outcome: o.clone(),
        imagined: (ma, mb),
    })
}

/// The arms' start, drawn back: of 4,000 random postures of the training ranges, the one whose
/// TCP is nearest (300, 0, 900) mm, above the robot's own side of the cell.
fn start_posture(
    chain: &Chain,
    ranges: Option<Vec<crate::kinematics::Limits>>,
    seed: u64,
) -> Result<Vec<f64>> {
    let free = babble(
        &chain.with_points(&["tcp"])?,
        &BabbleParams {
            samples: 4000,
            seed,
            noise_mm: 0.0,
            workspace: None,
            max_draws_per_sample: 1,
            ranges,
        },
    )?;
    (0..free.len())
        .min_by(|&i, &j| {
            let d = |k: usize| {
                let x = free.positions_of(k);
                (x[0] - 0.3).powi(2) + x[1].powi(2) + (x[2] - 0.9).powi(2)
            };
            d(i).total_cmp(&d(j))
        })
        .map(|i| free.joints_of(i).to_vec())
        .ok_or_else(|| Error::Invalid("no start posture".into()))
}

/// Two TX90L arms facing each other 1.3 m apart reach random goals in their shared workspace at
/// once; imagination predicts their closest approach through a links schema (points elbow,
/// wrist, tcp), and re-plans by waiting.
pub fn two_robots(links: &Schema, pairs: usize, seed: u64, log: Progress) -> Result<TwoRobots> {
    let model = builtin::load("staubli-tx90l")?;
    let chain = Chain::named(model.clone(), "arm")?.with_points(&["elbow", "wrist", "tcp"])?;
    let knowledge = Knowledge::Schema(Box::new(links.clone()));
    let ranges = crate::schema::eval::training_ranges(links);
    let twin = two_robots::tx90_links_twin(&model, &knowledge, ranges.as_deref())?;
    // The shared workspace, the same box in each base frame (mm).
    let shared = crate::babble::Aabb::new([0.45, -0.3, 0.3], [0.85, 0.3, 0.8])?;
    // The schema's error on fresh postures of its training ranges (every point).
    let stats = crate::schema::eval::evaluate(links, &chain, 20_000, seed + 1, None)?;
    let data = babble(
        &chain.with_points(&["tcp"])?,
        &BabbleParams {
            samples: 4000,
            seed,
            noise_mm: 0.0,
            workspace: Some(shared),
            max_draws_per_sample: 1_000_000,
            ranges: ranges.clone(),
        },
    )?;
    let start = start_posture(&chain, ranges.clone(), seed + 2)?;
    let mk = |base: Isometry3<f64>| two_robots::tx90(twin.clone(), base, start.clone());
    let a = mk(Isometry3::identity());
    let b = mk(Isometry3::from_parts(
        Translation3::new(1300.0, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
    ));
    let goal = |i: usize, robot: &Robot| {
        let x = data.positions_of(i % data.len());
        let p = robot.base * nalgebra::Point3::new(x[0] * 1e3, x[1] * 1e3, x[2] * 1e3);
        [p.x, p.y, p.z]
    };
    // Calibration: the links schema's largest error along imagined motions of this cell (a
    // separate draw of goals); the safety margin covers both robots' errors at once.
    let errs: Vec<f64> = (0..CALIBRATION)
        .into_par_iter()
        .map(|k| {
            let mut r = ChaCha8Rng::seed_from_u64(seed * 977 + 1_000_000 + k as u64);
            let g = goal(r.random_range(0..data.len()), &a);
            let (m, _) = a.imagine(&a.start, g, TAU_S, STEPS)?;
            two_robots::link_error(&a, &m)
        })
        .collect::<Result<_>>()?;
    let calib_max = errs.iter().cloned().fold(0.0, f64::max);
    let safety = 2.0 * calib_max;
    let outcomes: Vec<_> = (0..pairs)
        .into_par_iter()
        .map(|k| {
            let mut r = ChaCha8Rng::seed_from_u64(seed * 31 + k as u64);
            let (ia, ib) = (r.random_range(0..data.len()), r.random_range(0..data.len()));
            let (ga, gb) = (goal(ia, &a), goal(ib, &b));
            let o = two_robots::plan_pair(&a, ga, &b, gb, TAU_S, STEPS, safety, DT_S)?;
            Ok((ga, gb, o))
        })
        .collect::<Result<_>>()?;
    let count = |f: &dyn Fn(&PairOutcome) -> bool| outcomes.iter().filter(|(_, _, o)| f(o)).count();
    let mut plans: std::collections::BTreeMap<String, usize> = Default::default();
    for (_, _, o) in &outcomes {
        *plans.entry(o.plan.label().to_string()).or_default() += 1;
    }
    let predicted = count(&|o| o.predicted_collision);
    let fp = count(&|o| o.predicted_collision && !o.executed_collision);
    let s = TwoRobotSummary {
        pairs,
        safety_mm: safety,
        link_rmse_mm: stats.rmse_mm,
        link_max_mm: stats.max_mm,
        calibration_max_mm: calib_max,
        executed_collisions: count(&|o| o.executed_collision),
        predicted_collisions: predicted,
        false_negatives: count(&|o| o.executed_collision && !o.predicted_collision),
        false_positives: fp,
        false_positive_rate: fp as f64 / predicted.max(1) as f64,
        collisions_after_replanning: count(&|o| o.replanned_executed_mm < 0.0),
        plans: plans.into_iter().collect(),
    };
    log(&format!(
        "two robots: {} pairs, {} collide if run at once, {} predicted, {} missed, {} after re-planning",
        s.pairs,
        s.executed_collisions,
        s.predicted_collisions,
        s.false_negatives,
        s.collisions_after_replanning
    ));
    let fig11 = match outcomes.iter().find(|(_, _, o)| o.executed_collision) {
        Some((ga, gb, o)) => Some(fig11(&a, &b, *ga, *gb, o)?),
        None => None,
    };
    Ok(TwoRobots {
        summary: s,
        outcomes,
        model,
        robots: (a, b),
        fig11,
    })
}
