//! Pose goals' experiment: full-pose and one-axis success (the true hand within 1 mm
//! and 1°) and µs per reach, on the exact iCub arm and torso, the exact TX90L, and a TX90L
//! chain schema learnt from babbling with the hand's markers. Targets are the description's
//! own hand poses at random in-limit postures, so every one is reachable.

use nalgebra::{Isometry3, Vector3};

use crate::body::{Body, PoseGoal, PoseReach};
use crate::error::Result;
use crate::pmp::orientation::Orientation;

/// One row of the table.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PoseRow {
    /// The body, as the table labels it (robot, chain, exact or learnt).
    pub body: String,
    /// The kind of goal: `full pose` or `z axis only`.
    pub goal: &'static str,
    /// Number of goals tried.
    pub goals: usize,
    /// The true hand within 1 mm and 1° of the goal.
    pub success: f64,
    /// Mean distance of the true hand from the goal position (mm).
    pub mean_mm: f64,
    /// Mean orientation error of the true hand (deg).
    pub mean_deg: f64,
    /// One reach at a time on one thread (µs).
    pub median_us: f64,
    /// 90th percentile of the one-thread reach times (µs).
    pub p90_us: f64,
    /// All goals in one batch on every core (µs of wall time per goal).
    pub batch_us: f64,
    /// Imagined restarts per goal, mean.
    pub mean_restarts: f64,
    /// Steps of the kept relaxation, median over the goals reached without a restart, and the
    /// one-thread median time divided by it (µs per step).
    pub median_steps: usize,
    /// The one-thread median time of those goals divided by the median steps (µs per step).
    pub us_per_step: f64,
}

/// `n` goals: the description's hand poses at seeded random in-limit postures (full, or the z
/// axis alone).
pub(super) fn goals(body: &Body, n: usize, seed: u64, axis_only: bool) -> Result<Vec<PoseGoal>> {
    let chain = body.chain();
    let mut ws = chain.workspace();
    let mut poses = vec![Isometry3::identity(); chain.n_points()];
    body.twin()
        .truth
        .random_postures(n, seed)
        .into_iter()
        .map(|q| {
            chain.poses(&mut ws, &q, &mut poses)?;
            let p = poses[0];
            let orientation = if axis_only {
                let z = p.rotation * Vector3::z();
                Orientation::pointing("z", [z.x, z.y, z.z])?
            } else {
                Orientation::Full(p.rotation)
            };
            Ok(PoseGoal {
                position_m: p.translation.vector.into(),
                orientation,
            })
        })
        .collect()
}

fn row(name: &str, body: &Body, n: usize, seed: u64, axis_only: bool) -> Result<PoseRow> {
    let goals = goals(body, n, seed, axis_only)?;
    let t = std::time::Instant::now();
    let batch = body.reach_pose(&goals)?;
    let batch_us = t.elapsed().as_secs_f64() * 1e6 / n as f64;
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .map_err(|e| crate::Error::Invalid(format!("a one-thread pool: {e}")))?;
    let mut us = Vec::with_capacity(n);
    for g in &goals {
        let t = std::time::Instant::now();
        one.install(|| body.reach_pose(std::slice::from_ref(g)))?;
        us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    // `us` stays in goal order, beside `batch`; `sorted` gives the percentiles.
    let mut sorted = us.clone();
    sorted.sort_by(f64::total_cmp);
    let ok = |r: &PoseReach, g: &PoseGoal| r.within(g, 1.0, 1.0);
    let k = n.max(1) as f64;
    let mut steps: Vec<usize> = batch
        .iter()
        .filter(|r| r.reach.restarts == 0)
        .map(|r| r.reach.steps)
        .collect();
    steps.sort_unstable();
    let median_steps = steps.get(steps.len() / 2).copied().unwrap_or(0);
    let mut single: Vec<f64> = batch
        .iter()
        .zip(&us)
        .filter(|(r, _)| r.reach.restarts == 0)
        .map(|(_, t)| *t)
        .collect();
    let us_per_step = if steps.is_empty() {
        f64::NAN
    } else {
        single.sort_by(f64::total_cmp);
        single[single.len() / 2] / median_steps.max(1) as f64
    };
    Ok(PoseRow {
        body: name.to_string(),
        goal: if axis_only {
            "z axis only"
        } else {
            "full pose"
        },
        goals: n,
        success: batch.iter().zip(&goals).filter(|(r, g)| ok(r, g)).count() as f64 / k,
        mean_mm: batch
            .iter()
            .zip(&goals)
            .map(|(r, g)| r.reach.true_miss_m(g.position_m) * 1e3)
            .sum::<f64>()
            / k,
        mean_deg: batch
            .iter()
            .map(|r| r.true_orientation_error_rad.to_degrees())
            .sum::<f64>()
            / k,
        median_us: sorted[sorted.len() / 2],
        p90_us: sorted[sorted.len() * 9 / 10],
        batch_us,
        mean_restarts: batch.iter().map(|r| r.reach.restarts as f64).sum::<f64>() / k,
        median_steps,
        us_per_step,
    })
}

/// The lever of the pose goals' markers (m).
pub const LEVER_M: f64 = 0.1;

/// The table's rows, `n` goals each: full pose and one axis on the exact iCub arm and torso and
/// the exact TX90L, full pose on a TX90L chain schema learnt from babbling.
pub fn pose(n: usize) -> Result<Vec<PoseRow>> {
    use crate::babble::{BabbleParams, babble};
    use crate::schema::chain_fit::ChainFitParams;
    use crate::schema::fit::fit_chain_schema;
    let lever = LEVER_M;
    let icub = Body::builtin("icub")
        .chain("right_arm_torso")
        .exact()
        .pose_goals(lever)
        .restarts(20)
        .build()?;
    let tx90 = Body::builtin("staubli-tx90l")
        .chain("arm")
        .exact()
        .pose_goals(lever)
        .restarts(20)
        .build()?;
    let data = babble(
        tx90.chain(),
        &BabbleParams {
            samples: 2000,
            seed: 11,
            noise_mm: 0.5,
            ..BabbleParams::default()
        },
    )?;
    let (schema, _) = fit_chain_schema(
        &data,
        Some(tx90.chain()),
        false,
        &ChainFitParams::default(),
        &mut |_, _| true,
    )?;
    let learnt = Body::builtin("staubli-tx90l")
        .chain("arm")
        .schema(schema)
        .pose_goals(lever)
        .restarts(20)
        .build()?;
    Ok(vec![
        row("iCub right arm + torso (10 DoF), exact", &icub, n, 1, false)?,
        row("iCub right arm + torso (10 DoF), exact", &icub, n, 2, true)?,
        row("Staubli TX90L (6 DoF), exact", &tx90, n, 3, false)?,
        row("Staubli TX90L (6 DoF), exact", &tx90, n, 4, true)?,
        row(
            "Staubli TX90L, chain schema (2,000 samples, 0.5 mm noise)",
            &learnt,
            n,
            5,
            false,
        )?,
    ])
}
