//! Reaching reports (SPEC §7): Table 3 (24,000 reachable targets in the paper's
//! workspace, learnt schema and exact kinematics), the same over the whole joint range, the timing
//! table, Fig. 5d (targets in and outside the workspace), Fig. 5a–c (a mirror-symmetric bimanual
//! reach) and Fig. 7 (the torso recruited for a target the arm alone cannot reach).

use std::time::Instant;

use serde::Serialize;

use super::{Csv, ReportDir, plot};
use crate::babble::{Aabb, BabbleParams, babble};
use crate::body::Body;
use crate::error::{Error, Result};
use crate::kinematics::Chain;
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
            targets: 24_000,
            box_mm: [450.0, 770.0, -155.0, 155.0, 250.0, 450.0],
            seed: 11,
            restarts: 10,
            steps: 4,
            grid: [10, 10, 9],
            cloud: 300_000,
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

fn targets_from(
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

/// Floating-point operations of one relaxation step through a learnt map: the network's forward
/// pass and the three-output backward pass (2 per multiply-add), plus S = B A Bᵀ and Δq.
pub fn flops_per_step(net: &crate::schema::Network, dof: usize) -> f64 {
    let macs: usize = net
        .layers
        .iter()
        .map(|l| l.weights.nrows() * l.weights.ncols())
        .sum();
    let outputs = net.n_outputs();
    2.0 * (macs * (1 + outputs)) as f64 + 2.0 * (outputs * outputs * dof + 2 * outputs * dof) as f64
}

/// The body label of a learnt schema's rows.
/// The iCub's right arm over the torso, known as `k`, as the front door builds it.
fn arm_torso(model: &std::sync::Arc<crate::kinematics::Model>, k: &Knowledge) -> Result<Body> {
    Body::of_model(model)
        .arms(Arms::Right, true)
        .knowledge(k)
        .build()
}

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
    let macs: usize = net
        .layers
        .iter()
        .map(|l| l.weights.nrows() * l.weights.ncols())
        .sum();
    2.0 * (macs * (1 + no)) as f64 * n as f64 / t.elapsed().as_secs_f64() / 1e9
}

fn fmt_stats_row(s: &ReachStats) -> String {
    format!(
        "| {} | {} | {} | {:.3} | {:.3} | {:.2} / {:.2} / {:.2} | {:.3} | {:.2} | {:.1} | {:.2} % | {:.2} % | {} | {:.1} | {:.1} | {:.0} |",
        s.set,
        s.body,
        s.targets,
        s.rmse_mm,
        s.std_mm,
        s.rmse_axis_mm[0],
        s.rmse_axis_mm[1],
        s.rmse_axis_mm[2],
        s.median_mm,
        s.p99_mm,
        s.max_mm,
        100.0 * s.within_1mm,
        100.0 * s.reached_model,
        s.restarts_total,
        s.mean_steps,
        s.median_us_1thread,
        s.reaches_per_s
    )
}

/// Table 3, the whole-range set and the timing table (and, for the iCub, Figs. 5 and 7).
/// `compare`: a second learnt schema of the iCub reached with in the same run (its own rows).
pub fn reach_report(
    cfg: &ReachReportConfig,
    schema: &Schema,
    compare: Option<&Schema>,
    dir: &ReportDir,
    command: &str,
    log: &mut dyn FnMut(&str),
) -> Result<Vec<ReachStats>> {
    let model = crate::kinematics::builtin::load(&cfg.robot)?;
    let icub = cfg.robot.starts_with("icub");
    if compare.is_some() && !icub {
        return Err(Error::Invalid(
            "table3 compares two schemas on the iCub only".into(),
        ));
    }
    let learnt = Knowledge::Schema(Box::new(schema.clone()));
    let (twin_l, twin_e, chain) = if icub {
        let chain = Chain::named(model.clone(), "right_arm_torso")?.with_points(&["r_palm"])?;
        (
            arm_torso(&model, &learnt)?.twin().clone(),
            arm_torso(&model, &Knowledge::Exact)?.twin().clone(),
            chain,
        )
    } else {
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
        (t_l, t_e, chain)
    };
    let q0 = if icub {
        arm_torso(&model, &learnt)?.start().to_vec()
    } else {
        // A posture in the workspace: of 2,000 babbled in the box, the one whose point lies
        // nearest the box centre (a learnt schema is valid where it was trained).
        let data = babble(
            &chain,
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
            .min_by(|&i, &j| {
                dist(data.positions_of(i), &c).total_cmp(&dist(data.positions_of(j), &c))
            })
            .ok_or_else(|| Error::Invalid("no start posture in the box".into()))?;
        data.joints_of(best).to_vec()
    };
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
    let mut stats = Vec::new();
    let mut csv = Csv::new(&[
        "set",
        "body",
        "targets",
        "rmse_mm",
        "std_mm",
        "rmse_x_mm",
        "rmse_y_mm",
        "rmse_z_mm",
        "median_mm",
        "p99_mm",
        "max_mm",
        "within_1mm",
        "reached_model",
        "restarts",
        "mean_steps",
        "median_us_1thread",
        "p90_us_1thread",
        "reaches_per_s",
    ]);
    let single = BatchParams {
        restarts: Vec::new(),
        ..params.clone()
    };
    let mut runs: Vec<(&str, &Vec<Goal>, &str, &Twin, &BatchParams)> = vec![
        ("workspace box", &in_box, learnt_name, &twin_l, &params_l),
        (
            "workspace box",
            &in_box,
            "exact kinematics",
            &twin_e,
            &params,
        ),
        ("whole joint range", &whole, learnt_name, &twin_l, &params_l),
        (
            "whole joint range",
            &whole,
            "exact kinematics",
            &twin_e,
            &params,
        ),
        (
            "whole joint range",
            &whole,
            "exact kinematics (single start)",
            &twin_e,
            &single,
        ),
    ];
    if let Some((twin, p, name)) = &compared {
        runs.push(("workspace box", &in_box, name, twin, p));
        runs.push(("whole joint range", &whole, name, twin, p));
    }
    {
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
            csv.row(&[
                set.into(),
                body.into(),
                s.targets.to_string(),
                format!("{:.4}", s.rmse_mm),
                format!("{:.4}", s.std_mm),
                format!("{:.4}", s.rmse_axis_mm[0]),
                format!("{:.4}", s.rmse_axis_mm[1]),
                format!("{:.4}", s.rmse_axis_mm[2]),
                format!("{:.4}", s.median_mm),
                format!("{:.4}", s.p99_mm),
                format!("{:.3}", s.max_mm),
                format!("{:.5}", s.within_1mm),
                format!("{:.5}", s.reached_model),
                s.restarts_total.to_string(),
                format!("{:.2}", s.mean_steps),
                format!("{:.2}", s.median_us_1thread),
                format!("{:.2}", s.p90_us_1thread),
                format!("{:.0}", s.reaches_per_s),
            ]);
            stats.push(s);
        }
    }
    let learnt_box = &stats[0];
    let mut md = String::new();
    let b = cfg.box_mm;
    md.push_str(&format!(
        "# Reaching with the learnt body schema: Table 3, the whole joint range, timing\n\n\
         Regenerate: `{command}`\n\n\
         Robot `{}`, point `{point}`, schema `{}` ({}). Targets are reachable \
         by construction: the true forward kinematics of random in-limit postures (seeded), kept \
         when the point lies in the box x [{:.0}, {:.0}], y [{:.0}, {:.0}], z [{:.0}, {:.0}] mm \
         (the paper's workspace volume, {:.0} × {:.0} × {:.0} mm) or anywhere (whole joint range). \
         Every reach starts from the same posture ({} deg; for the iCub DARWIN's initial posture, \
         for an industrial arm the babbled posture nearest the box centre), relaxes with a minimum-jerk virtual \
         target in {} steps and an equilibrium phase, and may run up to {} imagined restarts \
         (seeded start postures: for the learnt schema, postures where it was learnt ({}); \
         for the exact body, anywhere in the limits) while the body model \
         says the goal is not reached; their time is counted. **The error is the distance from the target to the TRUE forward \
         kinematics of the final joint angles.**\n\n",
        cfg.robot,
        schema.meta.chain,
        schema.summary(),
        b[0],
        b[1],
        b[2],
        b[3],
        b[4],
        b[5],
        b[1] - b[0],
        b[3] - b[2],
        b[5] - b[4],
        q0.iter()
            .map(|v| format!("{:.0}", v.to_degrees()))
            .collect::<Vec<_>>()
            .join(", "),
        cfg.steps,
        cfg.restarts,
        if learnt_region.is_some() {
            "its point in the box it was learnt in"
        } else {
            "anywhere in the limits: it was learnt over the whole range"
        }
    ));
    md.push_str(
        "| set | body | targets | RMSE (mm) | std (mm) | RMSE x / y / z (mm) | median | p99 | max | ≤ 1 mm | reached (model) | restarts | steps | µs/reach (1 thread, median) | reaches/s (all cores) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for s in &stats {
        md.push_str(&fmt_stats_row(s));
        md.push('\n');
    }
    if icub {
        md.push_str(
            "\nPaper (Bhat et al. 2016, iCub simulator, 24,000 targets in the workspace): RMSE \
             3.073 mm, std 2.984 mm, per axis RMSE [4.12, 3.11, 1.30] mm. Peer numbers for \
             context: a compiled Levenberg–Marquardt IK solver on this chain gets 85 % \
             of whole-range targets within 1 mm from a single start (99.5 % with up to 100 \
             restarts) in 38 µs median.\n",
        );
    } else {
        md.push_str(
            "\nPaper (Bhat et al. 2016, Table 5a, TX90 simulated reaching): RMSE 0.0377 (cm in \
             the text: 0.377 mm).\n",
        );
    }
    // The largest weight matrix of the network (rows × columns).
    let timing = schema
        .mlp()
        .ok()
        .map(|net| (flops_per_step(net, twin_l.body.dof()), jacobian_rate(net)));
    if let (Ok(net), Some((flops, rate))) = (schema.mlp(), timing) {
        let achieved = flops * learnt_box.mean_steps / (learnt_box.median_us_1thread * 1e-6) / 1e9;
        let sizes = net.sizes();
        let widest = sizes
            .windows(2)
            .max_by_key(|w| w[0] * w[1])
            .map(|w| format!("{} × {}", w[1], w[0]))
            .unwrap_or_default();
        md.push_str(&format!(
            "\n## Timing\n\n\
         One relaxation step through the learnt map costs {flops:.0} floating-point operations \
         (network forward pass and the {}-output backward pass for the Jacobian, 2 per \
         multiply–add, plus S = B A Bᵀ and Δq). The compiled network's Jacobian kernel runs at \
         {rate:.1} GFLOP/s on one thread here; a whole reach (workspace box, learnt) averages \
         {:.1} steps in {:.1} µs median, i.e. {achieved:.1} GFLOP/s including the eigen-solve and \
         bookkeeping. For scale, this machine's measured single-thread 2000×2000 matrix multiply \
         reaches 48–52 GFLOP/s (facts/rust-deps.md): the small matrices of one step (at most \
         {widest}) keep a reach latency-bound, far from that peak. The machine is shared and noisy \
         (the same run varies by up to 2× from one minute to the next): each set ran three times \
         on one thread and three times on every core, and the least disturbed run of each is \
         reported.\n",
            net.n_outputs(),
            learnt_box.mean_steps,
            learnt_box.median_us_1thread,
        ));
    }
    dir.write("table3.csv", &csv.finish())?;
    dir.write(
        "table3.json",
        &serde_json::to_string_pretty(&serde_json::json!({
            "command": command,
            "robot": cfg.robot,
            "box_mm": cfg.box_mm,
            "start_posture_rad": q0,
            "flops_per_step": timing.map(|t| t.0),
            "jacobian_gflops_1thread": timing.map(|t| t.1),
            "sets": stats,
        }))
        .map_err(|e| Error::Invalid(format!("json: {e}")))?,
    )?;
    if icub {
        md.push_str(&figures_icub(cfg, schema, &twin_l, &twin_e, &q0, dir, log)?);
    }
    dir.write("table3.md", &md)?;
    Ok(stats)
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Figs. 5d, 5a–c and 7 for the iCub; returns their Markdown section.
fn figures_icub(
    cfg: &ReachReportConfig,
    schema: &Schema,
    twin_l: &Twin,
    twin_e: &Twin,
    q0: &[f64],
    dir: &ReportDir,
    log: &mut dyn FnMut(&str),
) -> Result<String> {
    let model = crate::kinematics::builtin::load(&cfg.robot)?;
    let chain = Chain::named(model.clone(), "right_arm_torso")?.with_points(&["r_palm"])?;
    let mut md = String::from("\n## Figures\n\n");
    // Fig. 5d: a grid around the workspace; the distance of each target to the reachable set is
    // estimated from a cloud of true palm positions over the whole joint range.
    let cloud = targets_from(&chain, cfg.cloud, cfg.seed + 2, None, None)?;
    let cloud: Vec<[f64; 3]> = cloud.iter().map(|g| g.targets[0]).collect();
    let b = cfg.box_mm;
    let lo = [b[0] - 250.0, b[2] - 200.0, b[4] - 150.0];
    let hi = [b[1] + 150.0, b[3] + 250.0, b[5] + 250.0];
    let g = cfg.grid;
    let mut goals = Vec::new();
    for i in 0..g[0] {
        for j in 0..g[1] {
            for k in 0..g[2] {
                let f = |n: usize, m: usize| n as f64 / (m.max(2) - 1) as f64;
                goals.push(Goal {
                    targets: vec![[
                        lo[0] + (hi[0] - lo[0]) * f(i, g[0]),
                        lo[1] + (hi[1] - lo[1]) * f(j, g[1]),
                        lo[2] + (hi[2] - lo[2]) * f(k, g[2]),
                    ]],
                });
            }
        }
    }
    let params = BatchParams {
        relax: RelaxParams::default(),
        points: vec!["r_palm".into()],
        stiffness: Stiffness::Isotropic(1.0),
        joint_field: JointField::default(),
        restarts: twin_l.body.random_postures(cfg.restarts, 1),
    };
    let mut csv = Csv::new(&[
        "x_mm",
        "y_mm",
        "z_mm",
        "distance_to_workspace_mm",
        "learnt_true_miss_mm",
        "exact_miss_mm",
    ]);
    let res_l = reach_all(&twin_l.body, &goals, q0, &params)?;
    let res_e = reach_all(&twin_e.body, &goals, q0, &params)?;
    // A sharper bound on the distance to the workspace: the best of many imagined restarts.
    let many = BatchParams {
        restarts: twin_e.body.random_postures(100, 7),
        relax: RelaxParams {
            reach_tolerance_mm: 1e-3,
            ..params.relax.clone()
        },
        ..params.clone()
    };
    let res_best = reach_all(&twin_e.body, &goals, q0, &many)?;
    let (mut pts_l, mut pts_e) = (Vec::new(), Vec::new());
    let (mut inside, mut outside_ok, mut outside) = (0, 0, 0);
    for (((goal, rl), re), rb) in goals.iter().zip(&res_l).zip(&res_e).zip(&res_best) {
        let t = goal.targets[0];
        let d_ws = cloud
            .iter()
            .map(|c| dist(c, &t))
            .fold(f64::INFINITY, f64::min)
            .min(rb.residual_mm);
        let miss_l = dist(&twin_l.true_positions(&rl.q, &[0])?, &t);
        let miss_e = dist(&twin_e.true_positions(&re.q, &[0])?, &t);
        pts_l.push((d_ws, miss_l));
        pts_e.push((d_ws, miss_e));
        if d_ws < 1.0 {
            inside += 1;
        } else {
            outside += 1;
            // Graceful: the body stops within 5 mm of the nearest reachable point found.
            if miss_e <= d_ws + 5.0 {
                outside_ok += 1;
            }
        }
        csv.row(&[
            format!("{:.2}", t[0]),
            format!("{:.2}", t[1]),
            format!("{:.2}", t[2]),
            format!("{d_ws:.3}"),
            format!("{miss_l:.3}"),
            format!("{miss_e:.3}"),
        ]);
    }
    dir.write("fig5d.csv", &csv.finish())?;
    let diag: Vec<(f64, f64)> = vec![
        (0.0, 0.0),
        (
            pts_e.iter().map(|p| p.0).fold(0.0, f64::max),
            pts_e.iter().map(|p| p.0).fold(0.0, f64::max),
        ),
    ];
    plot::scatter(
        &dir.path("fig5d.svg"),
        "Fig. 5d: distance to the target against distance of the target to the workspace",
        "target's distance to the nearest reachable point (mm)",
        "final distance to the target (mm)",
        &[
            ("exact kinematics", pts_e.clone()),
            ("learnt schema (true body)", pts_l.clone()),
        ],
        &[("y = x", diag)],
    )?;
    log(&format!(
        "fig 5d: {} targets, {inside} inside, {outside_ok} of {outside} outside stop within 5 mm of the nearest reachable distance",
        goals.len()
    ));
    md.push_str(&format!(
        "**Fig. 5d** (`fig5d.svg`, `fig5d.csv`): {} targets on a {}×{}×{} grid over x [{:.0}, \
         {:.0}], y [{:.0}, {:.0}], z [{:.0}, {:.0}] mm, in and outside the workspace. A \
         target's distance to the workspace is the smaller of its distance to the nearest of {} \
         true palm positions of random postures over the whole joint range and the best of 100 \
         imagined restarts of the exact body (below 1 mm counts as inside). Inside: {inside} \
         targets. Outside: {outside} targets; with the exact body and the default reach (up to \
         10 restarts), {outside_ok} of them end within 5 mm of that nearest reachable distance: \
         the arm extends toward the target and stops at the edge (graceful degradation, no \
         failure). The learnt schema was trained in the frontal box only, so far outside it the \
         schema itself is wrong; the plot shows both.\n\n",
        goals.len(),
        g[0],
        g[1],
        g[2],
        lo[0],
        hi[0],
        lo[1],
        hi[1],
        lo[2],
        hi[2],
        cloud.len()
    ));
    // Fig. 5a–c: mirror-symmetric bimanual reach with the learnt schema (left arm by the mirror
    // rule).
    let both = Body::of_model(&model)
        .arms(Arms::Both, true)
        .schema(schema.clone())
        .build()?;
    let qb = both.start().to_vec();
    let both = both.twin().body.clone();
    let right = [-300.0, 80.0, 40.0];
    let left = [right[0], -right[1], right[2]];
    let fields = Fields {
        attractors: vec![
            Attractor::new(&both, "r_palm", right, Stiffness::Isotropic(1.0))?,
            Attractor::new(&both, "l_palm", left, Stiffness::Isotropic(1.0))?,
        ],
        joint: JointField::default(),
    };
    let rp = RelaxParams {
        steps: 100,
        ..Default::default()
    };
    let mut traj = Trajectory::default();
    let s = Relaxation::new(&both).relax(&fields, &qb, &rp, Some(&mut traj))?;
    trajectory_plots(
        &dir.path("fig5abc.svg"),
        &both,
        &traj,
        &[0, 1],
        "Fig. 5a–c, bimanual",
    )?;
    dir.write("fig5abc.csv", &trajectory_csv(&both, &traj))?;
    let record = |net: &PmpNetwork, tr: &Trajectory, targets: &[(&str, [f64; 3])]| {
        let targets: Vec<(String, [f64; 3])> =
            targets.iter().map(|(p, t)| (p.to_string(), *t)).collect();
        tr.to_file(net, None, Some("the learnt schema".into()), &targets)
    };
    crate::view::reach::view(
        &model,
        &record(&both, &traj, &[("r_palm", right), ("l_palm", left)]),
        "Fig. 5a-c: a bimanual mirror reach",
    )?
    .write_html(&dir.path("fig5abc.html"))?;
    let qf = traj.q_at(traj.len() - 1);
    let asym = (0..7)
        .map(|k| (qf[3 + k] - qf[10 + k]).abs())
        .fold(0.0, f64::max)
        .to_degrees();
    md.push_str(&format!(
        "**Fig. 5a–c** (`fig5abc.svg` hand paths, `fig5abc-xyz.svg` x/y/z over time, \
         `fig5abc-joints.svg` the 17 joint angles, `fig5abc.csv`, `fig5abc.html` in 3D): both hands reach mirror \
         targets ({:.0}, ±{:.0}, {:.0}) mm at once, the torso shared (sum node) and the left arm \
         driven by the right arm's schema through the mirror rule. Verdict {:?}, residual \
         {:.4} mm (model); largest left/right joint difference {asym:.4}°; torso roll and yaw \
         end at {:.4}° and {:.4}°.\n\n",
        right[0],
        right[1],
        right[2],
        s.verdict,
        s.residual_mm,
        qf[1].to_degrees(),
        qf[2].to_degrees()
    ));
    // Fig. 7: the box target the arm alone misses by the most, which the torso makes reachable.
    let arm_alone = |k: &Knowledge| -> Result<PmpNetwork> {
        let b = Body::of_model(&model)
            .arms(Arms::Right, false)
            .knowledge(k)
            .build()?;
        Ok(b.twin().body.clone())
    };
    let alone = arm_alone(&Knowledge::Exact)?;
    let cand = targets_from(&chain, 2000, cfg.seed + 3, Some(cfg.aabb()?), None)?;
    let p0 = BatchParams {
        restarts: Vec::new(),
        ..params.clone()
    };
    let res_alone = reach_all(&alone, &cand, q0, &p0)?;
    let res_with = reach_all(&twin_e.body, &cand, q0, &p0)?;
    let pick = res_alone
        .iter()
        .zip(&res_with)
        .enumerate()
        .filter(|(_, (_, w))| w.verdict == Verdict::Reached)
        .max_by(|a, b| a.1.0.residual_mm.total_cmp(&b.1.0.residual_mm))
        .map(|(i, _)| i)
        .ok_or_else(|| Error::Invalid("fig 7: no candidate target".into()))?;
    let target = cand[pick].targets[0];
    let learnt_alone = arm_alone(&Knowledge::Schema(Box::new(schema.clone())))?;
    let f7 = |net: &PmpNetwork| -> Result<(Summary, Trajectory)> {
        let fields = Fields {
            attractors: vec![Attractor::new(
                net,
                "r_palm",
                target,
                Stiffness::Isotropic(1.0),
            )?],
            joint: JointField::default(),
        };
        let mut tr = Trajectory::default();
        let s = Relaxation::new(net).relax(&fields, q0, &rp, Some(&mut tr))?;
        Ok((s, tr))
    };
    let (s_alone, tr_alone) = f7(&learnt_alone)?;
    let (s_with, tr_with) = f7(&twin_l.body)?;
    let path = |tr: &Trajectory, a: usize, b: usize| -> Vec<(f64, f64)> {
        (0..tr.len())
            .map(|i| {
                let p = tr.point_at(i, 0);
                (p[a], p[b])
            })
            .collect()
    };
    plot::lines(
        &dir.path("fig7_paths.svg"),
        "Fig. 7: arm alone (torso frozen) and arm + torso, palm path (x, z)",
        "x (mm)",
        "z (mm)",
        &[
            ("arm alone", path(&tr_alone, 0, 2)),
            ("arm + torso", path(&tr_with, 0, 2)),
            (
                "target",
                vec![(target[0], target[2]), (target[0] + 0.01, target[2])],
            ),
        ],
        false,
    )?;
    let torso: Vec<(String, Vec<(f64, f64)>)> = ["torso_pitch", "torso_roll", "torso_yaw"]
        .iter()
        .enumerate()
        .map(|(j, n)| {
            (
                n.to_string(),
                (0..tr_with.len())
                    .map(|i| (tr_with.t[i], tr_with.q_at(i)[j].to_degrees()))
                    .collect(),
            )
        })
        .collect();
    let ts: Vec<(&str, Vec<(f64, f64)>)> =
        torso.iter().map(|(n, v)| (n.as_str(), v.clone())).collect();
    plot::lines(
        &dir.path("fig7_torso.svg"),
        "Fig. 7: torso joints over time (arm + torso)",
        "t (s)",
        "deg",
        &ts,
        false,
    )?;
    let mut v7 = crate::view::View::new("Fig. 7: the torso recruited");
    let icub = v7.add_robot(&model, nalgebra::Isometry3::identity(), &["r_palm"])?;
    for (net, tr, layer, label) in [
        (
            &learnt_alone,
            &tr_alone,
            "arm alone (torso frozen)",
            "arm alone: ",
        ),
        (&twin_l.body, &tr_with, "executed", "arm + torso: "),
    ] {
        let rec = record(net, tr, &[("r_palm", target)]);
        crate::view::reach::add_reach(&mut v7, icub, &model, &rec, layer, label)?;
    }
    v7.write_html(&dir.path("fig7.html"))?;
    let true_alone = dist(
        &twin_l.true_positions(tr_alone.q_at(tr_alone.len() - 1), &[0])?,
        &target,
    );
    let true_with = dist(
        &twin_l.true_positions(tr_with.q_at(tr_with.len() - 1), &[0])?,
        &target,
    );
    md.push_str(&format!(
        "**Fig. 7** (`fig7_paths.svg`, `fig7_torso.svg`, `fig7.html` in 3D): target ({:.1}, {:.1}, {:.1}) mm, the \
         one of 2,000 workspace targets the arm alone (exact body, torso frozen) misses by the \
         most while arm + torso reach it. Learnt schema, arm alone: {:?}, true distance \
         {true_alone:.1} mm. Arm + torso: {:?}, true distance {true_with:.2} mm.\n",
        target[0], target[1], target[2], s_alone.verdict, s_with.verdict
    ));
    log("figures 5a–c, 5d and 7 written");
    Ok(md)
}

/// A trajectory as CSV: time, joints (rad), every point (mm); the trajectory file's table
/// ([`crate::io::trajectory::TrajectoryFile::to_csv`]).
pub fn trajectory_csv(net: &PmpNetwork, traj: &Trajectory) -> String {
    traj.to_file(net, None, None, &[]).to_csv()
}

/// Three SVGs of a motion: the points' paths (x–y and x–z) at `path`, and `-xyz` (coordinates over
/// time) and `-joints` (joint angles over time) beside it.
pub fn trajectory_plots(
    path: &std::path::Path,
    net: &PmpNetwork,
    traj: &Trajectory,
    points: &[usize],
    title: &str,
) -> Result<()> {
    let mut series = Vec::new();
    for &p in points {
        for (a, b, tag) in [(0, 1, "x, y"), (0, 2, "x, z")] {
            series.push((
                format!("{} ({tag})", net.points[p]),
                (0..traj.len())
                    .map(|i| {
                        let v = traj.point_at(i, p);
                        (v[a], v[b])
                    })
                    .collect::<Vec<_>>(),
            ));
        }
    }
    let s: Vec<(&str, Vec<(f64, f64)>)> = series
        .iter()
        .map(|(n, v)| (n.as_str(), v.clone()))
        .collect();
    plot::lines(
        path,
        &format!("{title}: paths"),
        "x (mm)",
        "y or z (mm)",
        &s,
        false,
    )?;
    let with = |suffix: &str| {
        let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("plot");
        path.with_file_name(format!("{stem}-{suffix}.svg"))
    };
    let joints: Vec<(String, Vec<(f64, f64)>)> = net
        .joints
        .iter()
        .enumerate()
        .map(|(j, name)| {
            (
                name.clone(),
                (0..traj.len())
                    .map(|i| (traj.t[i], traj.q_at(i)[j].to_degrees()))
                    .collect(),
            )
        })
        .collect();
    let js: Vec<(&str, Vec<(f64, f64)>)> = joints
        .iter()
        .map(|(n, v)| (n.as_str(), v.clone()))
        .collect();
    plot::lines(
        &with("joints"),
        &format!("{title}: joint angles"),
        "t (s)",
        "deg",
        &js,
        false,
    )?;
    let mut xyz = Vec::new();
    for &p in points {
        for (k, ax) in ["x", "y", "z"].iter().enumerate() {
            xyz.push((
                format!("{} {ax}", net.points[p]),
                (0..traj.len())
                    .map(|i| (traj.t[i], traj.point_at(i, p)[k]))
                    .collect::<Vec<_>>(),
            ));
        }
    }
    let xs: Vec<(&str, Vec<(f64, f64)>)> =
        xyz.iter().map(|(n, v)| (n.as_str(), v.clone())).collect();
    plot::lines(
        &with("xyz"),
        &format!("{title}: position over time"),
        "t (s)",
        "mm",
        &xs,
        false,
    )?;
    Ok(())
}
