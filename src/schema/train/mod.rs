//! Learning the schema from babbling: Levenberg–Marquardt (the paper's method) with chunked
//! normal equations, Adam as a first-order alternative or warm start, early stopping on the
//! validation set. Deterministic for a seed and a thread count: every parallel sum is taken over
//! fixed chunks and added in order.
//!
//! LM never forms the full Jacobian: rows of ∂z/∂θ are filled for a chunk of samples (in
//! parallel), and JᵀJ is accumulated with faer's triangular matrix product; the damped system
//! (JᵀJ + μI) δ = −∇ is solved by faer's Cholesky. μ goes down ×`mu_dec` after a step that lowers
//! the training loss and up ×`mu_inc` until one does (Levenberg–Marquardt as in MATLAB's trainlm).
//!
//! The steps live by concept: `split` the data into scaled sets, `loss` the sums over
//! them, `adam` and `lm` one epoch of each optimiser; this module holds the parameters,
//! the state a run resumes from and the loop over epochs.

mod adam;
mod lm;
mod loss;
mod split;

use std::time::Instant;

use serde::{Deserialize, Serialize};

use self::loss::rmse_mm;
pub use self::loss::{half_squared_error, output_curvature};
use super::mlp::{JointEncoding, Network, Scaling};
use crate::error::{Error, Result};

/// Normalised inputs and targets of one set, row-major.
#[derive(Debug, Clone)]
pub struct Samples {
    /// Encoded, scaled inputs, `samples × n_in`.
    pub u: Vec<f64>,
    /// Target positions in network units, `samples × n_out`.
    pub z: Vec<f64>,
    /// Network inputs per sample (the encoding's width).
    pub n_in: usize,
    /// Outputs per sample: three per point.
    pub n_out: usize,
}

impl Samples {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.u.len() / self.n_in
    }
    /// Whether the set holds no sample.
    pub fn is_empty(&self) -> bool {
        self.u.is_empty()
    }
    pub(super) fn u(&self, i: usize) -> &[f64] {
        &self.u[i * self.n_in..(i + 1) * self.n_in]
    }
    pub(super) fn z(&self, i: usize) -> &[f64] {
        &self.z[i * self.n_out..(i + 1) * self.n_out]
    }
}

/// Training, validation and test sets in network units, with the scaling that maps them.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The training set: the samples the weights are fitted to.
    pub train: Samples,
    /// The validation set: early stopping and the choice of the best weights.
    pub val: Samples,
    /// The test set: reported only, never used for a decision.
    pub test: Samples,
    /// Input scaling: each linear joint to [-1, 1] over its training range (unless one was given).
    pub input: Scaling,
    /// Output scaling: centred on the training mean with one common scale, the largest coordinate's
    /// standard deviation (unless one was given).
    pub output: Scaling,
    /// How each joint enters the network (the inputs in `Samples` are encoded).
    pub encoding: Vec<JointEncoding>,
}

/// Sizes of a random split of a data set.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct SplitSizes {
    /// Samples in the training set.
    pub train: usize,
    /// Samples in the validation set.
    pub val: usize,
    /// Samples in the test set.
    pub test: usize,
}
/// Which optimiser trains the MLP schema.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Levenberg–Marquardt only (the paper's).
    Lm,
    /// Adam only.
    Adam,
    /// Adam epochs, then Levenberg–Marquardt.
    AdamLm,
}

/// How the Levenberg–Marquardt normal equations are damped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Damping {
    /// `μI`, as MATLAB's trainlm.
    Levenberg,
    /// `μ·diag(JᵀJ)`: each parameter damped relative to its own curvature.
    Marquardt,
}

/// How the LM damping follows each trial step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MuUpdate {
    /// ×`mu_dec` after an accepted step, ×`mu_inc` after a rejected one (MATLAB trainlm).
    Classic,
    /// From the gain ratio ρ = actual / predicted decrease of the loss (Nielsen 1999; Madsen,
    /// Nielsen & Tingleff 2004, §3.2): accepted: μ·max(1/3, 1 − (2ρ − 1)³); rejected: μ·ν with
    /// ν = 2, 4, 8, ... . The damping settles where the local model holds instead of jumping
    /// between decades.
    GainRatio,
}

impl MuUpdate {
    /// What a file written before the choice existed used.
    fn classic() -> MuUpdate {
        MuUpdate::Classic
    }

    /// The update named `s`: `gain-ratio` or `classic`.
    pub fn parse(s: &str) -> Result<MuUpdate> {
        match s {
            "gain-ratio" => Ok(MuUpdate::GainRatio),
            "classic" => Ok(MuUpdate::Classic),
            u => Err(Error::Invalid(format!(
                "unknown damping update '{u}' (gain-ratio, classic)"
            ))),
        }
    }
}

/// One parameters struct for the trainer.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrainParams {
    /// Which optimiser runs: Levenberg–Marquardt, Adam, or Adam then LM (default LM).
    pub method: Method,
    /// Levenberg–Marquardt epochs at most.
    pub lm_epochs: usize,
    /// Initial Levenberg–Marquardt damping μ (default 1e-3).
    pub mu_init: f64,
    /// Factor μ is multiplied by after an accepted step with [`MuUpdate::Classic`] (default 0.1).
    pub mu_dec: f64,
    /// Factor μ is multiplied by after a rejected step with [`MuUpdate::Classic`] (default 10).
    pub mu_inc: f64,
    /// Training stops when μ would exceed this without an accepted step (default 1e10).
    pub mu_max: f64,
    /// Damping of the normal equations: `μI` (Levenberg, MATLAB trainlm) or `μ·diag(JᵀJ)`
    /// (Marquardt: each parameter damped relative to its own curvature).
    pub damping: Damping,
    /// How μ follows each trial step (default gain ratio; a file without the field reads as
    /// classic).
    #[serde(default = "MuUpdate::classic")]
    pub mu_update: MuUpdate,
    /// Stop after this many epochs without a better validation error.
    pub max_fail: usize,
    /// Samples used for JᵀJ per epoch (a fresh random subset each epoch); `None` = all.
    pub curvature_samples: Option<usize>,
    /// Levenberg–Marquardt steps per JᵀJ (each with a fresh exact gradient and its own
    /// acceptance test); 1 is classic LM.
    pub steps_per_curvature: usize,
    /// Form each chunk's JᵀJ in f32 (about 1.6x faster here, same steps to 4 digits in a
    /// measured run) and add it to the f64 sum.
    pub curvature_f32: bool,
    /// Add the geodesic acceleration to each LM step (Transtrum & Sethna 2012): the second
    /// derivative of the outputs along the step, by a central difference, carried back through
    /// the same factor; the step bends along the curved valley of the loss.
    #[serde(default)]
    pub geodesic_acceleration: bool,
    /// Adam epochs (default 0).
    pub adam_epochs: usize,
    /// Samples per Adam mini-batch (default 256).
    pub adam_batch: usize,
    /// Adam's initial step size, decayed by a cosine over the phase to 2 % of it (default 3e-3).
    pub adam_lr: f64,
    /// Stop (keeping the best weights) once this much training time has passed.
    pub time_limit_s: Option<f64>,
    /// Seed of the Adam batch order and of the random JᵀJ subsets (default 1).
    pub seed: u64,
}

impl Default for TrainParams {
    fn default() -> Self {
        TrainParams {
            method: Method::Lm,
            lm_epochs: 100,
            mu_init: 1e-3,
            mu_dec: 0.1,
            mu_inc: 10.0,
            mu_max: 1e10,
            damping: Damping::Levenberg,
            mu_update: MuUpdate::GainRatio,
            max_fail: 6,
            curvature_samples: None,
            curvature_f32: true,
            steps_per_curvature: 1,
            geodesic_acceleration: false,
            adam_epochs: 0,
            adam_batch: 256,
            adam_lr: 3e-3,
            time_limit_s: None,
            seed: 1,
        }
    }
}

/// Errors after one epoch, in mm: root mean square of the Euclidean error of each point.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EpochRecord {
    /// Epoch number, from 1, counted over both phases.
    pub epoch: usize,
    /// Which optimiser ran the epoch: `adam` or `lm`.
    pub phase: String,
    /// On the training set.
    pub train_rmse_mm: f64,
    /// On the validation set (the training set's when there is none).
    pub val_rmse_mm: f64,
    /// On the test set.
    pub test_rmse_mm: f64,
    /// The damping μ at the end of the epoch.
    pub mu: f64,
    /// Wall time of the epoch (s).
    pub seconds: f64,
    /// Rate of the JᵀJ accumulation (useful flops, GFLOP/s), LM epochs only.
    pub curvature_gflops: Option<f64>,
}

/// Everything needed to continue a training run exactly where it stopped.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrainState {
    /// The current weights and biases, flattened as [`Network::params`] gives them.
    pub params: Vec<f64>,
    /// The weights with the lowest validation error so far.
    pub best_params: Vec<f64>,
    /// The lowest validation RMSE so far (mm; the training RMSE when there is no validation set).
    pub best_val: f64,
    /// Epochs in a row without a better validation error.
    pub fails: usize,
    /// The current Levenberg–Marquardt damping μ.
    pub mu: f64,
    /// Adam epochs run.
    pub adam_epochs_done: usize,
    /// Levenberg–Marquardt epochs run.
    pub lm_epochs_done: usize,
    /// Adam's first-moment estimate, one per parameter.
    pub adam_m: Vec<f64>,
    /// Adam's second-moment estimate, one per parameter.
    pub adam_v: Vec<f64>,
    /// Adam steps (mini-batches) taken, for the bias correction.
    pub adam_t: u64,
    /// Training time so far, summed over resumed sessions (s).
    pub elapsed_s: f64,
    /// One record per finished epoch.
    pub history: Vec<EpochRecord>,
    /// Whether training has stopped.
    pub finished: bool,
    /// Why training stopped (epoch limit, time limit, validation error rising, μ beyond `mu_max`,
    /// the observer); empty while it runs.
    pub stop_reason: String,
}

impl TrainState {
    /// A fresh run from `net`'s current weights: μ = `mu_init`, no epoch done.
    pub fn new(net: &Network, params: &TrainParams) -> TrainState {
        let p = net.params();
        TrainState {
            best_params: p.clone(),
            adam_m: vec![0.0; p.len()],
            adam_v: vec![0.0; p.len()],
            params: p,
            best_val: f64::INFINITY,
            fails: 0,
            mu: params.mu_init,
            adam_epochs_done: 0,
            lm_epochs_done: 0,
            adam_t: 0,
            elapsed_s: 0.0,
            history: Vec::new(),
            finished: false,
            stop_reason: String::new(),
        }
    }
}

/// What the trainer reports after each epoch; returning `false` stops training.
pub trait Observer {
    /// Called after every epoch with the network and the state; `Ok(false)` stops training.
    fn epoch(&mut self, net: &Network, state: &TrainState) -> Result<bool>;
}

impl<F: FnMut(&Network, &TrainState) -> Result<bool>> Observer for F {
    fn epoch(&mut self, net: &Network, state: &TrainState) -> Result<bool> {
        self(net, state)
    }
}

/// The largest curvature matrix JᵀJ Levenberg–Marquardt may hold (GiB, f64 and its f32 copy).
pub const MAX_CURVATURE_GIB: f64 = 8.0;
/// Train `net` on `data` from `state` (fresh or resumed). On return `net` holds the best
/// weights found (lowest validation error) and `state.finished` is set.
pub fn train(
    net: &mut Network,
    data: &Prepared,
    params: &TrainParams,
    state: &mut TrainState,
    observer: &mut dyn Observer,
) -> Result<()> {
    check_run(net, data, params, state)?;
    net.input = data.input.clone();
    net.output = data.output.clone();
    net.set_params(&state.params);
    let (adam_total, lm_total) = match params.method {
        Method::Lm => (0, params.lm_epochs),
        Method::Adam => (params.adam_epochs, 0),
        Method::AdamLm => (params.adam_epochs, params.lm_epochs),
    };
    let mut run = Run {
        data,
        params,
        observer,
        base_elapsed: state.elapsed_s,
        run_start: Instant::now(),
        adam_total,
        lm_total,
    };
    let all: Vec<usize> = (0..data.train.len()).collect();

    while state.adam_epochs_done < adam_total && !state.finished {
        let t0 = Instant::now();
        adam::epoch(net, data, params, state, &all, adam_total);
        let train_rmse = run.rmse(net, &data.train);
        run.finish_epoch(net, state, "adam", train_rmse, t0, None)?;
    }

    if state.lm_epochs_done == 0 && lm_total > 0 && params.method == Method::AdamLm {
        // Continue from the best Adam weights, with early stopping counted afresh.
        net.set_params(&state.best_params);
        state.fails = 0;
    }
    let mut curvature = lm::Curvature::new(net.n_params());
    while state.lm_epochs_done < lm_total && !state.finished {
        let t0 = Instant::now();
        let (accepted, gflops) = lm::epoch(net, data, params, state, &all, &mut curvature);
        state.lm_epochs_done += 1;
        let Some(new_loss) = accepted else {
            // The weights were restored to the epoch's start by the failed step.
            state.stop_reason = format!("damping reached mu_max {:e}", params.mu_max);
            state.finished = true;
            state.elapsed_s = run.elapsed();
            run.observer.epoch(net, state)?;
            break;
        };
        let train_rmse = rmse_mm(
            new_loss,
            data.train.len(),
            data.train.n_out,
            data.output.scale[0],
        );
        run.finish_epoch(net, state, "lm", train_rmse, t0, Some(gflops))?;
    }
    if !state.finished {
        state.finished = true;
        state.stop_reason = "epoch limit".into();
    }
    net.set_params(&state.best_params);
    Ok(())
}

/// Whether `state` fits `net`, the curvature fits in memory, the damping schedule can
/// converge and the data is encoded as the network reads it.
fn check_run(
    net: &Network,
    data: &Prepared,
    params: &TrainParams,
    state: &TrainState,
) -> Result<()> {
    if state.params.len() != net.n_params() {
        return Err(Error::Invalid(format!(
            "training state has {} parameters, the network {}",
            state.params.len(),
            net.n_params()
        )));
    }
    // Levenberg–Marquardt holds JᵀJ: P² numbers.
    let p = net.n_params() as f64;
    let curvature_gib = p * p * 12.0 / f64::from(1u32 << 30);
    if params.method != Method::Adam && curvature_gib > MAX_CURVATURE_GIB {
        return Err(Error::Invalid(format!(
            "Levenberg–Marquardt on {} weights would hold a {curvature_gib:.1} GiB curvature \
             matrix (the most is {MAX_CURVATURE_GIB} GiB): use fewer or narrower layers, or \
             --method adam",
            net.n_params()
        )));
    }
    if params.curvature_samples == Some(0) {
        return Err(Error::Invalid(
            "curvature_samples must be at least 1 (or unset: all training samples)".into(),
        ));
    }
    let damping_ok = params.mu_init > 0.0
        && params.mu_init.is_finite()
        && params.mu_dec > 0.0
        && params.mu_dec <= 1.0
        && params.mu_inc > 1.0
        && params.mu_inc.is_finite()
        && params.mu_max >= params.mu_init;
    if !damping_ok {
        return Err(Error::Invalid(format!(
            "damping schedule mu_init {:e}, mu_dec {}, mu_inc {}, mu_max {:e}: needs mu_init > 0, \
             0 < mu_dec <= 1, mu_inc > 1 and mu_max >= mu_init",
            params.mu_init, params.mu_dec, params.mu_inc, params.mu_max
        )));
    }
    if net.encoding != data.encoding {
        let names = |e: &[JointEncoding]| e.iter().map(|e| e.name()).collect::<Vec<_>>().join(", ");
        return Err(Error::Invalid(format!(
            "the network's input encoding [{}] is not the prepared data's [{}]",
            names(&net.encoding),
            names(&data.encoding)
        )));
    }
    Ok(())
}

/// One call of [`train`]: what every epoch's record and stopping rule read.
struct Run<'a> {
    data: &'a Prepared,
    params: &'a TrainParams,
    observer: &'a mut dyn Observer,
    /// Training time of earlier sessions (s).
    base_elapsed: f64,
    run_start: Instant,
    adam_total: usize,
    lm_total: usize,
}

impl Run<'_> {
    /// Training time so far, this session's added to the earlier ones (s).
    fn elapsed(&self) -> f64 {
        self.base_elapsed + self.run_start.elapsed().as_secs_f64()
    }

    /// RMSE of the network on a set (mm).
    fn rmse(&self, net: &Network, s: &Samples) -> f64 {
        rmse_mm(
            half_squared_error(net, s),
            s.len(),
            self.data.train.n_out,
            self.data.output.scale[0],
        )
    }

    /// Records the epoch, keeps the best weights, decides whether to stop (before the observer
    /// sees the state, so a checkpoint written there resumes to the same end).
    fn finish_epoch(
        &mut self,
        net: &Network,
        state: &mut TrainState,
        phase: &str,
        train_rmse: f64,
        epoch_start: Instant,
        gflops: Option<f64>,
    ) -> Result<()> {
        let (data, params) = (self.data, self.params);
        let val = if data.val.is_empty() {
            train_rmse
        } else {
            self.rmse(net, &data.val)
        };
        let test = self.rmse(net, &data.test);
        state.params = net.params();
        if val < state.best_val {
            state.best_val = val;
            state.best_params = state.params.clone();
            state.fails = 0;
        } else {
            state.fails += 1;
        }
        state.elapsed_s = self.elapsed();
        let epoch = state.history.len() + 1;
        state.history.push(EpochRecord {
            epoch,
            phase: phase.to_string(),
            train_rmse_mm: train_rmse,
            val_rmse_mm: val,
            test_rmse_mm: test,
            mu: state.mu,
            seconds: epoch_start.elapsed().as_secs_f64(),
            curvature_gflops: gflops,
        });
        let lm = phase == "lm";
        if lm && state.fails >= params.max_fail && !data.val.is_empty() {
            state.stop_reason = format!("validation error rose for {} epochs", params.max_fail);
            state.finished = true;
        } else if params.time_limit_s.is_some_and(|l| state.elapsed_s > l) {
            state.stop_reason = "time limit".into();
            state.finished = true;
        } else if state.adam_epochs_done >= self.adam_total && state.lm_epochs_done >= self.lm_total
        {
            state.stop_reason = "epoch limit".into();
            state.finished = true;
        }
        if !self.observer.epoch(net, state)? {
            state.stop_reason = "stopped by the observer".into();
            state.finished = true;
        }
        Ok(())
    }
}
