//! The paper's Tables 1–2 and Fig. 4 (learning the body schema), reproduced for any built-in
//! chain: the iCub 10-DoF arm + torso by default, the Staubli TX90L with its own settings.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::{Csv, ReportDir, plot};
use crate::babble::{Aabb, BabbleParams, Dataset, babble};
use crate::error::Result;
use crate::kinematics::{Chain, builtin};
use crate::schema::eval::{ErrorStats, evaluate};
use crate::schema::fit::fit;
use crate::schema::train::{EpochRecord, Samples, SplitSizes, TrainParams, TrainState};
use crate::schema::{Activation, Network, Schema};

/// Everything a schema report runs with (printed into the report).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SchemaReportConfig {
    /// The built-in robot.
    pub robot: String,
    /// The chain learnt (its name in the robot's description).
    pub chain: String,
    /// The point whose position the schema learns.
    pub point: String,
    /// Babbling box in the root frame (mm): xmin, xmax, ymin, ymax, zmin, zmax.
    pub box_mm: Option<[f64; 6]>,
    /// Per-joint babbling ranges (deg, `MIN:MAX` or `full`, comma-separated), if narrower.
    pub ranges_deg: Option<String>,
    /// Samples babbled once; every draw splits this pool.
    pub pool: usize,
    /// Seed of the babbling.
    pub babble_seed: u64,
    /// Random draws of training, validation and test sets from the pool (Table 1).
    pub draws: usize,
    /// Sizes of each draw's training, validation and test sets.
    pub split: SplitSizes,
    /// Training-set sizes of Table 2 (validation and test as in `split`).
    pub table2_sizes: Vec<usize>,
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Hidden activations: one for all layers, or one per layer.
    pub activations: Vec<Activation>,
    /// Training parameters (Levenberg–Marquardt, and the optional Adam phase).
    pub params: TrainParams,
    /// Fresh postures (uniform in the limits, inside the box) to check against the true body.
    pub fresh_samples: usize,
    /// The paper's figures for this robot, for the side-by-side tables.
    pub paper: PaperFigures,
}

/// The paper's published figures for one robot, shown beside ours in Tables 1 and 2.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PaperFigures {
    /// (RMSE, std) mm for training, test, validation (Table 1), if the paper gives them.
    pub table1: Option<[(f64, f64); 3]>,
    /// (training size, training RMSE mm) (Table 2).
    pub table2: Vec<(usize, f64)>,
    /// The figures' source and what they were measured on.
    pub note: String,
}

impl SchemaReportConfig {
    /// The paper's iCub experiment: 10-DoF right arm + torso, 200,000 babbled samples in a
    /// 275 × 200 × 120 mm box, five draws of 100,000 / 20,000 / 20,000, a 10-48-55-3 tanh net.
    pub fn icub() -> SchemaReportConfig {
        SchemaReportConfig {
            robot: "icub".into(),
            chain: "right_arm_torso".into(),
            point: "r_palm".into(),
            // 275 x 200 x 120 mm (the paper's volume); placed in front of the right shoulder,
            // centred on the hand of the original code's reaching start, (-303, 9, 23) mm,
            // shifted 41 mm to the right (the paper does not give the placement).
            box_mm: Some([-440.0, -165.0, -50.0, 150.0, -37.0, 83.0]),
            ranges_deg: None,
            pool: 200_000,
            babble_seed: 1,
            draws: 5,
            split: SplitSizes {
                train: 100_000,
                val: 20_000,
                test: 20_000,
            },
            table2_sizes: vec![100_000, 60_000, 30_000, 10_000, 5_000],
            hidden: vec![48, 55],
            activations: vec![Activation::Tanh],
            params: TrainParams {
                method: crate::schema::train::Method::AdamLm,
                adam_epochs: 30,
                lm_epochs: 1000,
                curvature_samples: Some(10_000),
                max_fail: 8,
                time_limit_s: Some(14.5 * 60.0),
                ..TrainParams::default()
            },
            fresh_samples: 20_000,
            paper: PaperFigures {
                table1: Some([(0.810, 1.911), (1.039, 2.784), (1.101, 2.974)]),
                table2: vec![
                    (100_000, 0.810),
                    (60_000, 3.179),
                    (30_000, 27.22),
                    (10_000, 58.66),
                    (5_000, 310.7),
                ],
                note:
                    "Bhat et al. 2016, Tables 1-2: iCub simulator, MATLAB trainlm, 10-48-55-3 tanh"
                        .into(),
            },
        }
    }

    /// The TX90L: 6-32-41-3 tanh (the original implementation's industrial networks), TCP in a
    /// 320 × 310 × 200 mm box (the size of the original training volume) in front of the robot.
    pub fn tx90l() -> SchemaReportConfig {
        SchemaReportConfig {
            robot: "staubli-tx90l".into(),
            chain: "arm".into(),
            point: "tcp".into(),
            box_mm: Some([450.0, 770.0, -155.0, 155.0, 250.0, 450.0]),
            // The wrist folded one way (j4 within ±90°, not ±270°; j6, which does not move the
            // TCP, held at 0): the original's industrial data sets also sampled sub-ranges
            // (facts §3.4). The reaching report keeps the arm in these ranges.
            ranges_deg: Some("-60:60,full,full,-90:90,full,0:0".into()),
            hidden: vec![32, 41],
            paper: PaperFigures {
                table1: None,
                table2: vec![],
                note: "Bhat et al. 2016: TX90 reaching error 0.0377 cm (0.377 mm); no learning table for the industrial arms".into(),
            },
            ..SchemaReportConfig::icub()
        }
    }

    /// Small sizes for tests and smoke runs (seconds).
    pub fn quick(mut self) -> SchemaReportConfig {
        self.pool = 3_000;
        self.draws = 2;
        self.split = SplitSizes {
            train: 2_000,
            val: 500,
            test: 500,
        };
        self.table2_sizes = vec![2_000, 1_000];
        self.hidden = vec![12];
        self.params.adam_epochs = 3;
        self.params.lm_epochs = 4;
        self.params.curvature_samples = None;
        self.fresh_samples = 1_000;
        self
    }

    fn chain(&self) -> Result<Chain> {
        Chain::named(builtin::load(&self.robot)?, &self.chain)?.with_points(&[&self.point])
    }

    fn workspace(&self) -> Result<Option<Aabb>> {
        self.box_mm
            .map(|b| {
                Aabb::new(
                    [b[0] * 1e-3, b[2] * 1e-3, b[4] * 1e-3],
                    [b[1] * 1e-3, b[3] * 1e-3, b[5] * 1e-3],
                )
            })
            .transpose()
    }

    fn pool(&self) -> Result<Dataset> {
        babble(
            &self.chain()?,
            &BabbleParams {
                samples: self.pool,
                seed: self.babble_seed,
                workspace: self.workspace()?,
                ranges: self
                    .ranges_deg
                    .as_deref()
                    .map(|r| crate::babble::parse_ranges_deg(r, &self.chain()?))
                    .transpose()?,
                ..BabbleParams::default()
            },
        )
    }
}

/// Error statistics of a network on one prepared set (targets as babbled).
pub fn set_stats(net: &Network, s: &Samples) -> ErrorStats {
    let mut ws = net.workspace();
    let (mut pred, mut truth) = (Vec::new(), Vec::new());
    for i in 0..s.len() {
        let a = net.forward_normalized(&mut ws, &s.u[i * s.n_in..(i + 1) * s.n_in]);
        for (k, v) in a.iter().enumerate() {
            pred.push(v * net.output.scale[k] + net.output.offset[k]);
            let z = s.z[i * s.n_out + k];
            truth.push(z * net.output.scale[k] + net.output.offset[k]);
        }
    }
    ErrorStats::from_positions(&pred, &truth)
}

/// One draw's outcome.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DrawResult {
    /// The draw's number, from 1.
    pub draw: usize,
    /// Training-set size.
    pub train_size: usize,
    /// Errors on the training set.
    pub train: ErrorStats,
    /// Errors on the validation set.
    pub val: ErrorStats,
    /// Errors on the test set.
    pub test: ErrorStats,
    /// Fresh postures against the true kinematics.
    pub fresh: ErrorStats,
    /// Training epochs run.
    pub epochs: usize,
    /// Training wall time (s).
    pub seconds: f64,
    /// Why training stopped.
    pub stop_reason: String,
    /// Mean rate of the Levenberg–Marquardt curvature accumulation (GFLOP/s); `None` without LM
    /// epochs.
    pub mean_curvature_gflops: Option<f64>,
}

/// A draw's result, its schema and training state, and (target, network) x of its test set.
struct DrawOutcome {
    result: DrawResult,
    schema: Schema,
    state: TrainState,
    regression: Vec<(f64, f64)>,
}

fn run_draw(
    cfg: &SchemaReportConfig,
    pool: &Dataset,
    split: SplitSizes,
    draw: usize,
    log: &mut dyn FnMut(&str),
) -> Result<DrawOutcome> {
    let params = TrainParams {
        seed: cfg.params.seed + draw as u64 - 1,
        ..cfg.params.clone()
    };
    let label = format!("draw {draw}, {} training samples", split.train);
    let mut observer = |_: &Network, st: &TrainState| -> Result<bool> {
        let r = st.history.last().expect("an epoch");
        log(&format!(
            "  {label}: epoch {:>3} {:<4} train {:.4} val {:.4} test {:.4} mm ({:.1} s)",
            r.epoch, r.phase, r.train_rmse_mm, r.val_rmse_mm, r.test_rmse_mm, r.seconds
        ));
        Ok(true)
    };
    let t = Instant::now();
    let (schema, state, prepared) = fit(
        pool,
        split,
        &cfg.hidden,
        &cfg.activations,
        &params,
        &mut observer,
    )?;
    let seconds = t.elapsed().as_secs_f64();
    // Fresh postures inside the same box, from a seed no draw uses for babbling.
    let fresh = evaluate(
        &schema,
        &cfg.chain()?,
        cfg.fresh_samples,
        1_000_000 + draw as u64,
        cfg.workspace()?,
    )?;
    let gf: Vec<f64> = state
        .history
        .iter()
        .filter_map(|r| r.curvature_gflops)
        .collect();
    // Regression points: the x axis of the test set.
    let net = schema.mlp()?;
    let mut ws = net.workspace();
    let s = &prepared.test;
    let reg: Vec<(f64, f64)> = (0..s.len().min(3000))
        .map(|i| {
            let a = net.forward_normalized(&mut ws, &s.u[i * s.n_in..(i + 1) * s.n_in]);
            let to_mm = |z: f64| (z * net.output.scale[0] + net.output.offset[0]) * 1e3;
            (to_mm(s.z[i * s.n_out]), to_mm(a[0]))
        })
        .collect();
    Ok(DrawOutcome {
        result: DrawResult {
            draw,
            train_size: split.train,
            train: set_stats(net, &prepared.train),
            val: set_stats(net, &prepared.val),
            test: set_stats(net, &prepared.test),
            fresh,
            epochs: state.history.len(),
            seconds,
            stop_reason: state.stop_reason.clone(),
            mean_curvature_gflops: (!gf.is_empty())
                .then(|| gf.iter().sum::<f64>() / gf.len() as f64),
        },
        schema,
        state,
        regression: reg,
    })
}

fn header(title: &str, cfg: &SchemaReportConfig, command: &str) -> Result<String> {
    Ok(format!(
        "# {title}\n\nRegenerate: `{command}`\n\nRobot `{}`, chain `{}`, point `{}`; babbling box (mm, root frame) {}; joint ranges (deg) {}; pool {} samples (seed {}); network {}-{}-{} {} hidden, linear output; training parameters `{}`.\n\nRMSE is the root mean square of the Euclidean error of the point (mm); std is the standard deviation of that error. The per-coordinate RMSE (MATLAB's `mse` convention, which the paper probably used) is RMSE/√3. The paper's \"std\" is larger than its RMSE, which no standard deviation of an error norm can be (RMSE² = mean² + std²), so it measures something the paper does not define; compare RMSEs.\n\n",
        cfg.robot,
        cfg.chain,
        cfg.point,
        cfg.box_mm
            .map_or("none (whole joint range)".to_string(), |b| format!(
                "x [{}, {}], y [{}, {}], z [{}, {}]",
                b[0], b[1], b[2], b[3], b[4], b[5]
            )),
        cfg.ranges_deg.as_deref().unwrap_or("the joint limits"),
        cfg.pool,
        cfg.babble_seed,
        cfg.chain()?.dof(),
        cfg.hidden
            .iter()
            .map(|h| h.to_string())
            .collect::<Vec<_>>()
            .join("-"),
        3,
        cfg.activations
            .iter()
            .map(|a| a.name())
            .collect::<Vec<_>>()
            .join(","),
        serde_json::to_string(&cfg.params).expect("json"),
    ))
}

/// Table 1 (five random draws), Fig. 4 (error curves of draw 1, regression plot of x on its
/// test set). Writes `table1.md`, `table1.csv`, `fig4_curves.svg`, `fig4_regression.svg`, and the
/// best draw's schema as `best.safetensors`.
pub fn table1(
    cfg: &SchemaReportConfig,
    dir: &ReportDir,
    command: &str,
    log: &mut dyn FnMut(&str),
) -> Result<Vec<DrawResult>> {
    let t = Instant::now();
    let pool = cfg.pool()?;
    log(&format!(
        "babbled {} samples ({} draws) in {:.1} s",
        pool.len(),
        pool.meta.draws.unwrap_or(0),
        t.elapsed().as_secs_f64()
    ));
    let mut results = Vec::new();
    let mut best: Option<(f64, Schema)> = None;
    let mut curves: Vec<EpochRecord> = Vec::new();
    for draw in 1..=cfg.draws {
        let DrawOutcome {
            result: r,
            schema,
            state,
            regression: reg,
        } = run_draw(cfg, &pool, cfg.split, draw, log)?;
        if draw == 1 {
            curves = state.history.clone();
            plot::regression(
                &dir.path("fig4_regression.svg"),
                &format!("Fig. 4b: {} x on the test set, draw 1 (mm)", cfg.point),
                "x (mm)",
                &reg,
            )?;
        }
        if best.as_ref().is_none_or(|(v, _)| r.val.rmse_mm < *v) {
            best = Some((r.val.rmse_mm, schema));
        }
        log(&format!(
            "draw {draw}: train {:.4} val {:.4} test {:.4} fresh {:.4} mm, {} epochs, {:.0} s ({})",
            r.train.rmse_mm,
            r.val.rmse_mm,
            r.test.rmse_mm,
            r.fresh.rmse_mm,
            r.epochs,
            r.seconds,
            r.stop_reason
        ));
        results.push(r);
    }
    let series =
        |f: fn(&EpochRecord) -> f64| curves.iter().map(|r| (r.epoch as f64, f(r))).collect();
    plot::lines(
        &dir.path("fig4_curves.svg"),
        "Fig. 4a: RMSE per epoch, draw 1",
        "epoch",
        "RMSE (mm)",
        &[
            ("training", series(|r| r.train_rmse_mm)),
            ("validation", series(|r| r.val_rmse_mm)),
            ("test", series(|r| r.test_rmse_mm)),
        ],
        true,
    )?;
    if let Some((_, s)) = &best {
        s.save(&dir.path("best.safetensors"))?;
    }

    let mut csv = Csv::new(&[
        "draw",
        "train_rmse_mm",
        "train_std_mm",
        "val_rmse_mm",
        "val_std_mm",
        "test_rmse_mm",
        "test_std_mm",
        "fresh_rmse_mm",
        "fresh_max_mm",
        "epochs",
        "seconds",
        "jtj_gflops",
    ]);
    let mut md = header(
        &format!(
            "Table 1: learning the body schema, {} random draws",
            cfg.draws
        ),
        cfg,
        command,
    )?;
    md.push_str("| draw | train RMSE | train std | val RMSE | val std | test RMSE | test std | fresh-body RMSE | fresh max | epochs | time (s) | JᵀJ GFLOP/s |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &results {
        let g = r
            .mean_curvature_gflops
            .map_or("-".into(), |g| format!("{g:.0}"));
        md.push_str(&format!(
            "| {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.3} | {} | {:.0} | {g} |\n",
            r.draw, r.train.rmse_mm, r.train.std_mm, r.val.rmse_mm, r.val.std_mm, r.test.rmse_mm,
            r.test.std_mm, r.fresh.rmse_mm, r.fresh.max_mm, r.epochs, r.seconds
        ));
        csv.row(&[
            r.draw.to_string(),
            r.train.rmse_mm.to_string(),
            r.train.std_mm.to_string(),
            r.val.rmse_mm.to_string(),
            r.val.std_mm.to_string(),
            r.test.rmse_mm.to_string(),
            r.test.std_mm.to_string(),
            r.fresh.rmse_mm.to_string(),
            r.fresh.max_mm.to_string(),
            r.epochs.to_string(),
            r.seconds.to_string(),
            r.mean_curvature_gflops
                .map_or(String::new(), |g| g.to_string()),
        ]);
    }
    let mean =
        |f: fn(&DrawResult) -> f64| results.iter().map(f).sum::<f64>() / results.len() as f64;
    md.push_str(&format!(
        "| **mean** | **{:.4}** | {:.4} | **{:.4}** | {:.4} | **{:.4}** | {:.4} | **{:.4}** | | | {:.0} | |\n",
        mean(|r| r.train.rmse_mm),
        mean(|r| r.train.std_mm),
        mean(|r| r.val.rmse_mm),
        mean(|r| r.val.std_mm),
        mean(|r| r.test.rmse_mm),
        mean(|r| r.test.std_mm),
        mean(|r| r.fresh.rmse_mm),
        mean(|r| r.seconds),
    ));
    if let Some(p) = cfg.paper.table1 {
        md.push_str(&format!(
            "| paper (mean of 5) | {} | {} | {} | {} | {} | {} | | | | | |\n",
            p[0].0, p[0].1, p[2].0, p[2].1, p[1].0, p[1].1
        ));
    }
    md.push_str(&format!(
        "\nPer-coordinate test RMSE (mean of draws): {:.4} mm. Paper: {}.\n\nFig. 4: `fig4_curves.svg` (error per epoch, draw 1), `fig4_regression.svg` (network against target x on the test set of draw 1). The schema of the draw with the lowest validation error is `best.safetensors`.\n",
        mean(|r| r.test.rmse_per_coordinate_mm),
        cfg.paper.note
    ));
    dir.write("table1.md", &md)?;
    dir.write("table1.csv", &csv.finish())?;
    dir.write(
        "table1.json",
        &serde_json::to_string_pretty(&results).expect("json"),
    )?;
    Ok(results)
}

/// Table 2: training RMSE against training-set size (one draw each, same validation and test
/// sizes). Writes `table2.md` and `table2.csv`.
pub fn table2(
    cfg: &SchemaReportConfig,
    dir: &ReportDir,
    command: &str,
    log: &mut dyn FnMut(&str),
) -> Result<Vec<DrawResult>> {
    let pool = cfg.pool()?;
    let mut results = Vec::new();
    for &n in &cfg.table2_sizes {
        let split = SplitSizes {
            train: n,
            ..cfg.split
        };
        let r = run_draw(cfg, &pool, split, 1, log)?.result;
        log(&format!(
            "{n} training samples: train {:.4} test {:.4} fresh {:.4} mm ({:.0} s)",
            r.train.rmse_mm, r.test.rmse_mm, r.fresh.rmse_mm, r.seconds
        ));
        results.push(r);
    }
    // The kinematic-chain schema from the first n samples of the same pool.
    let chain = cfg.chain()?;
    let mut chains = Vec::new();
    for &n in &cfg.table2_sizes {
        let mut d = pool.clone();
        let n = n.min(d.len());
        d.q.truncate(n * d.n_joints());
        d.x.truncate(n * d.n_outputs());
        d.meta.samples = n;
        let t = std::time::Instant::now();
        let schema = crate::schema::fit::chain_schema_of(&d, Some(&chain))?;
        let secs = t.elapsed().as_secs_f64();
        let inside =
            crate::schema::eval::evaluate(&schema, &chain, 20_000, 1_000_003, cfg.workspace()?)?;
        let whole = crate::schema::eval::evaluate(&schema, &chain, 20_000, 1_000_003, None)?;
        log(&format!(
            "{n} samples, chain schema: fresh {:.2e} mm in the box, {:.2e} mm whole range ({secs:.1} s)",
            inside.rmse_mm, whole.rmse_mm
        ));
        chains.push((inside.rmse_mm, whole.rmse_mm, secs));
    }
    let mut md = header(
        "Table 2: training RMSE against training-set size",
        cfg,
        command,
    )?;
    md.push_str(
        "The chain-schema columns: a kinematic-chain schema (`bodyschema train`'s default) learnt \
         from the first n samples of the same pool (all of them, no split), scored on 20,000 fresh \
         postures in the box and over the whole joint range.\n\n",
    );
    md.push_str("| training samples | train RMSE | val RMSE | test RMSE | fresh-body RMSE | epochs | time (s) | paper train RMSE | chain schema, fresh in the box | chain schema, whole joint range | chain time (s) |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    let mut csv = Csv::new(&[
        "train_samples",
        "train_rmse_mm",
        "val_rmse_mm",
        "test_rmse_mm",
        "fresh_rmse_mm",
        "epochs",
        "seconds",
        "paper_train_rmse_mm",
        "chain_fresh_rmse_mm",
        "chain_whole_range_rmse_mm",
        "chain_seconds",
    ]);
    for (r, c) in results.iter().zip(&chains) {
        let paper = cfg
            .paper
            .table2
            .iter()
            .find(|(n, _)| *n == r.train_size)
            .map_or("-".to_string(), |(_, v)| v.to_string());
        md.push_str(&format!(
            "| {} | {:.4} | {:.4} | {:.4} | {:.4} | {} | {:.0} | {paper} | {:.1e} | {:.1e} | {:.1} |\n",
            r.train_size,
            r.train.rmse_mm,
            r.val.rmse_mm,
            r.test.rmse_mm,
            r.fresh.rmse_mm,
            r.epochs,
            r.seconds,
            c.0,
            c.1,
            c.2
        ));
        csv.row(&[
            r.train_size.to_string(),
            r.train.rmse_mm.to_string(),
            r.val.rmse_mm.to_string(),
            r.test.rmse_mm.to_string(),
            r.fresh.rmse_mm.to_string(),
            r.epochs.to_string(),
            r.seconds.to_string(),
            paper,
            c.0.to_string(),
            c.1.to_string(),
            c.2.to_string(),
        ]);
    }
    dir.write("table2.md", &md)?;
    dir.write("table2.csv", &csv.finish())?;
    Ok(results)
}
