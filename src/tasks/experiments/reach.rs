//! Reaching experiments (SPEC §7): Table 3 (reachable targets in the paper's workspace, learnt
//! schema and exact kinematics), the same over the whole joint range and the timing; for the
//! iCub also Figs. 5 and 7 ([`super::reach_figures`]).

use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use super::Progress;
use super::reach_figures::{IcubFigures, figures_icub};
use crate::babble::{Aabb, BabbleParams, babble};
use crate::body::Body;
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model};
use crate::pmp::batch::{BatchParams, Goal, ReachResult, reach_all};
use crate::pmp::preset::{self, Arms, Knowledge, Twin};
use crate::pmp::*;
use crate::schema::compiled::CompiledNetwork;
use crate::schema::{Network, Schema};

/// What a reaching report runs.
#[derive(Debug, Clone)]
pub struct ReachReportConfig {
    /// The built-in robot reached with.
    pub robot: String,
    /// Reachable targets per set (the paper: 24,000).
    pub targets: usize,
    /// Workspace box (mm): xmin, xmax, ymin, ymax, zmin, zmax.
    pub box_mm: [f64; 6],
    /// Seed of the targets, the restart postures and the other random draws.
    pub seed: u64,
    /// Imagined restarts per reach (random postures in the limits).
    pub restarts: usize,
    /// Relaxation steps over the motion.
    pub steps: usize,
    /// Targets of Fig. 5d (in and outside the workspace).
    pub grid: [usize; 3],
    /// Reachable cloud for the distance to the workspace (Fig. 5d).
    pub cloud: usize,
}

impl ReachReportConfig {
    /// The paper's iCub set-up: the right arm + torso, the frontal workspace box of the schema.
    pub fn icub() -> ReachReportConfig {
        ReachReportConfig {
            robot: "icub".into(),
            targets: 24_000,
            box_mm: [-440.0, -165.0, -50.0, 150.0, -37.0, 83.0],
            seed: 11,
            restarts: 10,
            steps: 4,
            grid: [10, 10, 9],
            cloud: 300_000,
        }
    }

    /// The TX90L with its TCP, in the schema report's box.
    pub fn tx90l() -> ReachReportConfig {
        ReachReportConfig {
            robot: "staubli-tx90l".into(),
            box_mm: [450.0, 770.0, -155.0, 155.0, 250.0, 450.0],
            ..ReachReportConfig::icub()
        }
    }

    /// Small sizes, to check the pipeline in seconds.
    pub fn quick(mut self) -> Self {
        self.targets = 300;
        self.grid = [4, 4, 3];
        self.cloud = 20_000;
        self
    }

    /// The workspace box in metres.
    pub fn aabb(&self) -> Result<Aabb> {
        let b = self.box_mm.map(|v| v * 1e-3);
        Aabb::new([b[0], b[2], b[4]], [b[1], b[3], b[5]])
    }
}

/// Error statistics of one reaching set against the true body.
#[derive(Debug, Clone, Serialize)]
pub struct ReachStats {
    /// The target set: `workspace box` or `whole joint range`.
    pub set: String,
    /// The body reached with: a learnt schema or the exact kinematics.
    pub body: String,
    /// Number of targets.
    pub targets: usize,
    /// RMSE of the true hand's distance from the target (mm).
    pub rmse_mm: f64,
    /// Standard deviation of that distance (mm).
    pub std_mm: f64,
    /// RMSE along x, y and z (mm).
    pub rmse_axis_mm: [f64; 3],
    /// Median distance (mm).
    pub median_mm: f64,
    /// 99th percentile of the distance (mm).
    pub p99_mm: f64,
    /// Largest distance (mm).
    pub max_mm: f64,
    /// Share of targets the true hand ends within 1 mm of (0–1).
    pub within_1mm: f64,
    /// Share of targets the true hand ends within 5 mm of (0–1).
    pub within_5mm: f64,
    /// Share of reaches the body model judged reached (0–1).
    pub reached_model: f64,
    /// Imagined restarts run over the whole set.
    pub restarts_total: usize,
    /// Relaxation steps per reach, mean.
    pub mean_steps: f64,
    /// Median and 90th percentile time per reach on one thread (µs), restarts included.
    pub median_us_1thread: f64,
    /// 90th percentile of the one-thread times (µs).
    pub p90_us_1thread: f64,
    /// Reaches per second with every core (batch).
    pub reaches_per_s: f64,
    /// Wall time of the batch on every core (s).
    pub batch_wall_s: f64,
}

/// Table 3, the whole-range set and the timing, and for the iCub Figs. 5 and 7.
pub struct Table3 {
    /// The robot's model.
    pub model: Arc<Model>,
    /// The point reached with.
    pub point: String,
    /// The start posture of every reach (rad).
    pub q0: Vec<f64>,
    /// The learnt schema was learnt in a box (its restarts keep to it).
    pub learnt_in_box: bool,
    /// One row per set and body.
    pub stats: Vec<ReachStats>,
    /// The learnt map's cost: floating-point operations per step, the Jacobian kernel's
    /// GFLOP/s on one thread, its outputs and its widest weight matrix ("rows × columns").
    pub timing: Option<MapTiming>,
    /// The iCub's figures.
    pub figures: Option<IcubFigures>,
}

/// The learnt map's cost per relaxation step, measured.
pub struct MapTiming {
    /// Floating-point operations of one step ([`flops_per_step`]).
    pub flops: f64,
    /// The compiled Jacobian's rate on one thread (GFLOP/s).
    pub rate_gflops: f64,
    /// The network's outputs.
    pub outputs: usize,
    /// Its widest weight matrix, "rows × columns".
    pub widest: String,
}

fn stats_of(
    set: &str,
    body: &str,
    goals: &[Goal],
    results: &[ReachResult],
    twin: &Twin,
    times: Timings,
) -> Result<ReachStats> {
    let mut err = Vec::with_capacity(goals.len());
    let mut axis = [0.0; 3];
    for (g, r) in goals.iter().zip(results) {
        let t = twin.true_positions(&r.q, &[0])?;
        let d: Vec<f64> = (0..3).map(|k| t[k] - g.targets[0][k]).collect();
        for k in 0..3 {
            axis[k] += d[k] * d[k];
        }
        err.push((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt());
    }
    let n = err.len() as f64;
    let mean = err.iter().sum::<f64>() / n;
    let rmse = (err.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    let std = (err.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
    let mut sorted = err.clone();
    sorted.sort_by(f64::total_cmp);
    let q = |p: f64| sorted[((sorted.len() - 1) as f64 * p).round() as usize];
    let (mut t1, wall) = times;
    t1.sort_by(f64::total_cmp);
    let tq = |p: f64| t1[((t1.len() - 1) as f64 * p).round() as usize];
    Ok(ReachStats {
        set: set.into(),
        body: body.into(),
        targets: goals.len(),
        rmse_mm: rmse,
        std_mm: std,
        rmse_axis_mm: axis.map(|a| (a / n).sqrt()),
        median_mm: q(0.5),
        p99_mm: q(0.99),
        max_mm: *sorted.last().unwrap_or(&0.0),
        within_1mm: err.iter().filter(|e| **e <= 1.0).count() as f64 / n,
        within_5mm: err.iter().filter(|e| **e <= 5.0).count() as f64 / n,
        reached_model: results
            .iter()
            .filter(|r| r.verdict == Verdict::Reached)
            .count() as f64
            / n,
        restarts_total: results.iter().map(|r| r.restarts).sum(),
        mean_steps: results.iter().map(|r| r.steps as f64).sum::<f64>() / n,
        median_us_1thread: tq(0.5),
        p90_us_1thread: tq(0.9),
        reaches_per_s: n / wall,
        batch_wall_s: wall,
    })
}

/// Per-reach times on one thread (µs) and the wall time of the batch on every core (s).
type Timings = (Vec<f64>, f64);

/// Runs a batch on one thread (per-reach times) and on every core (throughput).
fn timed_batch(
    net: &PmpNetwork,
    goals: &[Goal],
    q0: &[f64],
    params: &BatchParams,
) -> Result<(Vec<ReachResult>, Timings)> {
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .map_err(|e| Error::Invalid(format!("thread pool: {e}")))?;
    // The machine is shared: of three runs, the least disturbed (lowest median, shortest wall
    // time) is reported.
    let mut times: Vec<f64> = Vec::new();
    let mut best_median = f64::INFINITY;
    for _ in 0..3 {
        let single = one.install(|| reach_all(net, goals, q0, params))?;
        let mut t: Vec<f64> = single.iter().map(|r| r.time_us).collect();
        let mut sorted = t.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        if median < best_median {
            best_median = median;
            times = std::mem::take(&mut t);
        }
    }
    let mut wall = f64::INFINITY;
    let mut results = Vec::new();
    for _ in 0..3 {
        let t = Instant::now();
        results = reach_all(net, goals, q0, params)?;
        wall = wall.min(t.elapsed().as_secs_f64());
    }
    Ok((results, (times, wall)))
}

pub(super) fn targets_from(
    chain: &Chain,
    n: usize,
    seed: u64,
    workspace: Option<Aabb>,
    ranges: Option<Vec<crate::kinematics::Limits>>,
) -> Result<Vec<Goal>> {
    let data = babble(
        chain,
        &BabbleParams {
            samples: n,
            seed,
            noise_mm: 0.0,
            workspace,
            max_draws_per_sample: 100_000,
            ranges,
        },
    )?;
    Ok((0..data.len())
        .map(|i| {
            let x = data.positions_of(i);
            Goal {
                targets: vec![[x[0] * 1e3, x[1] * 1e3, x[2] * 1e3]],
            }
        })
        .collect())
}

/// Multiply–adds of one forward pass through `net`'s weight matrices.
fn macs(net: &Network) -> usize {
    net.layers
        .iter()
        .map(|l| l.weights.nrows() * l.weights.ncols())
        .sum()
}

/// Floating-point operations of one relaxation step through a learnt map: the network's forward
/// pass and the three-output backward pass (2 per multiply-add), plus S = B A Bᵀ and Δq.
pub fn flops_per_step(net: &Network, dof: usize) -> f64 {
    let outputs = net.n_outputs();
    2.0 * (macs(net) * (1 + outputs)) as f64
        + 2.0 * (outputs * outputs * dof + 2 * outputs * dof) as f64
}

/// The iCub's right arm over the torso, known as `k`, as the front door builds it.
fn arm_torso(model: &Arc<Model>, k: &Knowledge) -> Result<Body> {
    Body::of_model(model)
        .arms(Arms::Right, true)
        .knowledge(k)
        .build()
}

/// The body label of a learnt schema's rows.
fn learnt_label(s: &Schema) -> &'static str {
    match s.kind() {
        crate::schema::SchemaKind::Mlp => "learnt MLP",
        crate::schema::SchemaKind::Chain => "learnt chain schema",
        crate::schema::SchemaKind::Hybrid => "learnt hybrid schema",
    }
}

/// Measured rate of the compiled network's Jacobian on one thread (GFLOP/s, forward + backward).
fn jacobian_rate(net: &Network) -> f64 {
    let c = CompiledNetwork::new(net);
    let mut ws = c.workspace();
    let (ni, no) = (c.n_inputs(), c.n_outputs());
    let q = vec![0.1; ni];
    let mut x = vec![0.0; no];
    let mut j = vec![0.0; ni * no];
    let n = 50_000;
    let t = Instant::now();
    for _ in 0..n {
        c.jacobian(&mut ws, &q, &mut x, &mut j);
        std::hint::black_box(&j);
    }
    2.0 * (macs(net) * (1 + no)) as f64 * n as f64 / t.elapsed().as_secs_f64() / 1e9
}

pub(super) fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// The twins reached with (learnt, exact) and the chain of the reached point.
fn twins(model: &Arc<Model>, schema: &Schema, icub: bool) -> Result<(Twin, Twin, Chain)> {
    let learnt = Knowledge::Schema(Box::new(schema.clone()));
    if icub {
        let chain = Chain::named(model.clone(), "right_arm_torso")?.with_points(&["r_palm"])?;
        return Ok((
            arm_torso(model, &learnt)?.twin().clone(),
            arm_torso(model, &Knowledge::Exact)?.twin().clone(),
            chain,
        ));
    }
    let chain = Chain::named(model.clone(), &schema.meta.chain)?;
    let mut t_l = preset::chain_twin(&chain, &learnt)?;
    let pts = schema.points();
    let pts: Vec<&str> = pts.iter().map(String::as_str).collect();
    let chain = chain.with_points(&pts)?;
    let mut t_e = preset::chain_twin(&chain, &Knowledge::Exact)?;
    // A schema learnt in narrower joint ranges is valid there: the reach keeps to them.
    if let Some(r) = crate::schema::eval::training_ranges(schema) {
        for net in [&mut t_l.body, &mut t_l.truth, &mut t_e.body, &mut t_e.truth] {
            net.restrict_limits(&r)?;
        }
    }
    Ok((t_l, t_e, chain))
}

/// The start posture of every reach: the iCub's, or for an industrial arm, of 2,000 postures
/// babbled in the box, the one whose point lies nearest the box centre (a learnt schema is
/// valid where it was trained).
fn start_posture(
    cfg: &ReachReportConfig,
    model: &Arc<Model>,
    schema: &Schema,
    chain: &Chain,
    icub: bool,
) -> Result<Vec<f64>> {
    if icub {
        let learnt = Knowledge::Schema(Box::new(schema.clone()));
        return Ok(arm_torso(model, &learnt)?.start().to_vec());
    }
    let data = babble(
        chain,
        &BabbleParams {
            samples: 2000,
            seed: cfg.seed + 4,
            noise_mm: 0.0,
            workspace: Some(cfg.aabb()?),
            max_draws_per_sample: 100_000,
            ranges: crate::schema::eval::training_ranges(schema),
        },
    )?;
    let b = cfg.box_mm;
    let c = [
        0.5e-3 * (b[0] + b[1]),
        0.5e-3 * (b[2] + b[3]),
        0.5e-3 * (b[4] + b[5]),
    ];
    let best = (0..data.len())
        .min_by(|&i, &j| dist(data.positions_of(i), &c).total_cmp(&dist(data.positions_of(j), &c)))
        .ok_or_else(|| Error::Invalid("no start posture in the box".into()))?;
    Ok(data.joints_of(best).to_vec())
}

/// Table 3, the whole-range set and the timing (and, for the iCub, Figs. 5 and 7).
/// `compare`: a second learnt schema of the iCub reached with in the same run (its own rows).
pub fn table3(
    cfg: &ReachReportConfig,
    schema: &Schema,
    compare: Option<&Schema>,
    log: Progress,
) -> Result<Table3> {
    let model = crate::kinematics::builtin::load(&cfg.robot)?;
    let icub = cfg.robot.starts_with("icub");
    if compare.is_some() && !icub {
        return Err(Error::Invalid(
            "table3 compares two schemas on the iCub only".into(),
        ));
    }
    let (twin_l, twin_e, chain) = twins(&model, schema, icub)?;
    let q0 = start_posture(cfg, &model, schema, &chain, icub)?;
    let point = twin_l.body.points[0].clone();
    let params = BatchParams {
        relax: RelaxParams {
            steps: cfg.steps,
            ..Default::default()
        },
        points: vec![point.clone()],
        stiffness: Stiffness::Isotropic(1.0),
        joint_field: JointField::default(),
        restarts: twin_l.body.random_postures(cfg.restarts, 1),
    };
    let t = Instant::now();
    // Targets from the postures the body may take: the joint limits, or the schema's training
    // ranges where the reach keeps to them.
    let ranges = (!icub)
        .then(|| crate::schema::eval::training_ranges(schema))
        .flatten();
    // The learnt schema's restarts start where it was learnt (for a schema learnt in a box,
    // postures whose point lies in that box): from a posture outside it extrapolates, and its
    // "reached" there can be far from the truth. A schema learnt over the whole range restarts
    // anywhere.
    let learnt_region = crate::schema::eval::training_box(schema)?;
    let trusted_restarts = |s: &Schema| -> Result<BatchParams> {
        let trusted = babble(
            &chain,
            &BabbleParams {
                samples: cfg.restarts,
                seed: cfg.seed + 5,
                noise_mm: 0.0,
                workspace: crate::schema::eval::training_box(s)?,
                max_draws_per_sample: 100_000,
                ranges: ranges.clone(),
            },
        )?;
        Ok(BatchParams {
            restarts: (0..trusted.len())
                .map(|i| trusted.joints_of(i).to_vec())
                .collect(),
            ..params.clone()
        })
    };
    let params_l = trusted_restarts(schema)?;
    let learnt_name = learnt_label(schema);
    let compared = match compare {
        Some(c) => {
            let twin = arm_torso(&model, &Knowledge::Schema(Box::new(c.clone())))?
                .twin()
                .clone();
            Some((twin, trusted_restarts(c)?, learnt_label(c)))
        }
        None => None,
    };
    let in_box = targets_from(
        &chain,
        cfg.targets,
        cfg.seed,
        Some(cfg.aabb()?),
        ranges.clone(),
    )?;
    let whole = targets_from(&chain, cfg.targets, cfg.seed + 1, None, ranges.clone())?;
    log(&format!(
        "targets: {} in the box, {} over the whole range ({:.1} s)",
        in_box.len(),
        whole.len(),
        t.elapsed().as_secs_f64()
    ));
    let single = BatchParams {
        restarts: Vec::new(),
        ..params.clone()
    };
    let (box_set, whole_set, exact) = ("workspace box", "whole joint range", "exact kinematics");
    let mut runs: Vec<(&str, &Vec<Goal>, &str, &Twin, &BatchParams)> = vec![
        (box_set, &in_box, learnt_name, &twin_l, &params_l),
        (box_set, &in_box, exact, &twin_e, &params),
        (whole_set, &whole, learnt_name, &twin_l, &params_l),
        (whole_set, &whole, exact, &twin_e, &params),
        (
            whole_set,
            &whole,
            "exact kinematics (single start)",
            &twin_e,
            &single,
        ),
    ];
    if let Some((twin, p, name)) = &compared {
        runs.push((box_set, &in_box, name, twin, p));
        runs.push((whole_set, &whole, name, twin, p));
    }
    let mut stats = Vec::new();
    for (set, goals, body, twin, params) in runs {
        let (results, times) = timed_batch(&twin.body, goals, &q0, params)?;
        let s = stats_of(set, body, goals, &results, twin, times)?;
        log(&format!(
            "{set}, {body}: RMSE {:.3} mm, {:.2} % within 1 mm, median {:.1} µs/reach, {:.0} reaches/s",
            s.rmse_mm,
            100.0 * s.within_1mm,
            s.median_us_1thread,
            s.reaches_per_s
        ));
        stats.push(s);
    }
    let timing = schema.mlp().ok().map(|net| {
        let sizes = net.sizes();
        MapTiming {
            flops: flops_per_step(net, twin_l.body.dof()),
            rate_gflops: jacobian_rate(net),
            outputs: net.n_outputs(),
            widest: sizes
                .windows(2)
                .max_by_key(|w| w[0] * w[1])
                .map(|w| format!("{} × {}", w[1], w[0]))
                .unwrap_or_default(),
        }
    });
    let figures = if icub {
        Some(figures_icub(cfg, schema, &twin_l, &twin_e, &q0, log)?)
    } else {
        None
    };
    Ok(Table3 {
        model,
        point,
        q0,
        learnt_in_box: learnt_region.is_some(),
        stats,
        timing,
        figures,
    })
}
