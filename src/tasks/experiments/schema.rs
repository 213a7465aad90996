//! Learning the body schema (the paper's Tables 1–2 and Fig. 4) for any built-in chain: the
//! iCub 10-DoF arm + torso by default, the Staubli TX90L with its own settings.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::Progress;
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

    /// The chain learnt, with its point.
    pub fn chain(&self) -> Result<Chain> {
        Chain::named(builtin::load(&self.robot)?, &self.chain)?.with_points(&[&self.point])
    }

    /// The babbling box in metres.
    pub fn workspace(&self) -> Result<Option<Aabb>> {
        self.box_mm
            .map(|b| {
                Aabb::new(
                    [b[0] * 1e-3, b[2] * 1e-3, b[4] * 1e-3],
                    [b[1] * 1e-3, b[3] * 1e-3, b[5] * 1e-3],
                )
            })
            .transpose()
    }

    /// The babbled pool every draw splits.
    pub fn pool(&self) -> Result<Dataset> {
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
    log: Progress,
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

/// Table 1 and Fig. 4: the draws, draw 1's error curves and regression points, the schema of
/// the draw with the lowest validation error.
pub struct Table1 {
    /// One result per draw.
    pub draws: Vec<DrawResult>,
    /// Draw 1's error per epoch.
    pub curves: Vec<EpochRecord>,
    /// Draw 1's (target, network) x on its test set (mm).
    pub regression: Vec<(f64, f64)>,
    /// The best draw's schema.
    pub best: Option<Schema>,
}

/// Table 1 (random draws of one pool), Fig. 4 (error curves of draw 1, regression plot of x on
/// its test set) and the best draw's schema.
pub fn table1(cfg: &SchemaReportConfig, log: Progress) -> Result<Table1> {
    let t = Instant::now();
    let pool = cfg.pool()?;
    log(&format!(
        "babbled {} samples ({} draws) in {:.1} s",
        pool.len(),
        pool.meta.draws.unwrap_or(0),
        t.elapsed().as_secs_f64()
    ));
    let mut draws = Vec::new();
    let mut best: Option<(f64, Schema)> = None;
    let mut curves: Vec<EpochRecord> = Vec::new();
    let mut regression = Vec::new();
    for draw in 1..=cfg.draws {
        let DrawOutcome {
            result: r,
            schema,
            state,
            regression: reg,
        } = run_draw(cfg, &pool, cfg.split, draw, log)?;
        if draw == 1 {
            curves = state.history.clone();
            regression = reg;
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
        draws.push(r);
    }
    Ok(Table1 {
        draws,
        curves,
        regression,
        best: best.map(|(_, s)| s),
    })
}

/// A kinematic-chain schema learnt from the first samples of the pool, scored on fresh
/// postures.
#[derive(Debug, Clone, Serialize)]
pub struct ChainRow {
    /// Its RMSE on 20,000 fresh postures in the box (mm).
    pub in_box_mm: f64,
    /// Its RMSE over the whole joint range (mm).
    pub whole_range_mm: f64,
    /// The fit's wall time (s).
    pub seconds: f64,
}

/// Table 2: one draw per training-set size, and a chain schema from as many samples.
pub struct Table2 {
    /// One result per size.
    pub draws: Vec<DrawResult>,
    /// One chain schema per size.
    pub chains: Vec<ChainRow>,
}

/// Table 2: training RMSE against training-set size (one draw each, same validation and test
/// sizes), and the kinematic-chain schema from the first n samples of the same pool.
pub fn table2(cfg: &SchemaReportConfig, log: Progress) -> Result<Table2> {
    let pool = cfg.pool()?;
    let mut draws = Vec::new();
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
        draws.push(r);
    }
    let chain = cfg.chain()?;
    let mut chains = Vec::new();
    for &n in &cfg.table2_sizes {
        let mut d = pool.clone();
        let n = n.min(d.len());
        d.q.truncate(n * d.n_joints());
        d.x.truncate(n * d.n_outputs());
        d.meta.samples = n;
        let t = Instant::now();
        let schema = crate::schema::fit::chain_schema_of(&d, Some(&chain))?;
        let secs = t.elapsed().as_secs_f64();
        let inside = evaluate(&schema, &chain, 20_000, 1_000_003, cfg.workspace()?)?;
        let whole = evaluate(&schema, &chain, 20_000, 1_000_003, None)?;
        log(&format!(
            "{n} samples, chain schema: fresh {:.2e} mm in the box, {:.2e} mm whole range ({secs:.1} s)",
            inside.rmse_mm, whole.rmse_mm
        ));
        chains.push(ChainRow {
            in_box_mm: inside.rmse_mm,
            whole_range_mm: whole.rmse_mm,
            seconds: secs,
        });
    }
    Ok(Table2 { draws, chains })
}
