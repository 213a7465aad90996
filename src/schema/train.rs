//! Learning the schema from babbling: Levenberg–Marquardt (the paper's method) with chunked
//! normal equations, Adam as a first-order alternative or warm start, early stopping on the
//! validation set. Deterministic for a seed and a thread count: every parallel sum is taken over
//! fixed chunks and added in order.
//!
//! LM never forms the full Jacobian: rows of ∂z/∂θ are filled for a chunk of samples (in
//! parallel), and JᵀJ is accumulated with faer's triangular matrix product; the damped system
//! (JᵀJ + μI) δ = −∇ is solved by faer's Cholesky. μ goes down ×`mu_dec` after a step that lowers
//! the training loss and up ×`mu_inc` until one does (Levenberg–Marquardt as in MATLAB's trainlm).

use std::time::Instant;

use faer::linalg::matmul::triangular::{BlockStructure, matmul};
use faer::{Accum, Mat, MatRef, Par, Side};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::mlp::{Encoder, JointEncoding, Network, Scaling, encoded_width};
use crate::babble::Dataset;
use crate::error::{Error, Result};

/// Samples per chunk of the JᵀJ accumulation (rows = chunk × outputs).
const CURVATURE_CHUNK: usize = 2048;
/// Samples per chunk of loss and gradient sums.
const SUM_CHUNK: usize = 512;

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
    fn u(&self, i: usize) -> &[f64] {
        &self.u[i * self.n_in..(i + 1) * self.n_in]
    }
    fn z(&self, i: usize) -> &[f64] {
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

impl Prepared {
    /// Draw a random split of `data` (seeded) and scale it: inputs to [-1, 1] over the training
    /// range, outputs centred with one common scale (so the loss is isotropic in metres).
    pub fn split(data: &Dataset, sizes: SplitSizes, seed: u64) -> Result<Prepared> {
        let linear = vec![JointEncoding::Linear; data.n_joints()];
        Prepared::split_scaled(data, sizes, seed, None, &linear)
    }

    /// The same split with the joints entering as `encoding` says, and in a given (input,
    /// output) scaling when there is one, e.g. that of a network to continue training from,
    /// whose weights only mean something in their own units.
    pub fn split_scaled(
        data: &Dataset,
        sizes: SplitSizes,
        seed: u64,
        scaling: Option<(&Scaling, &Scaling)>,
        encoding: &[JointEncoding],
    ) -> Result<Prepared> {
        let n = data.len();
        if encoding.len() != data.n_joints() {
            return Err(Error::Invalid(format!(
                "an input encoding of {} joints for a data set of {}",
                encoding.len(),
                data.n_joints()
            )));
        }
        let need = sizes.train + sizes.val + sizes.test;
        if n == 0 {
            return Err(Error::Invalid("the data set has no samples".into()));
        }
        if sizes.train == 0 || sizes.val == 0 || sizes.test == 0 || need > n {
            return Err(Error::Invalid(format!(
                "split {}/{}/{} (train/val/test) needs at least one sample in each part and \
                 {need} in all; the data set has {n}",
                sizes.train, sizes.val, sizes.test
            )));
        }
        let mut idx: Vec<usize> = (0..n).collect();
        idx.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
        let (tr, rest) = idx.split_at(sizes.train);
        let (va, rest) = rest.split_at(sizes.val);
        let te = &rest[..sizes.test];
        let (nj, no) = (data.n_joints(), data.n_outputs());
        let mut lo = vec![f64::INFINITY; nj];
        let mut hi = vec![f64::NEG_INFINITY; nj];
        let mut mean = vec![0.0; no];
        for &i in tr {
            for (k, &v) in data.joints_of(i).iter().enumerate() {
                lo[k] = lo[k].min(v);
                hi[k] = hi[k].max(v);
            }
            for (k, &v) in data.positions_of(i).iter().enumerate() {
                mean[k] += v / tr.len() as f64;
            }
        }
        let mut var: f64 = 0.0;
        for (k, m) in mean.iter().enumerate() {
            let v = tr
                .iter()
                .map(|&i| (data.positions_of(i)[k] - m).powi(2))
                .sum::<f64>()
                / tr.len() as f64;
            var = var.max(v);
        }
        let sd = var.sqrt().max(1e-9);
        let (input, output) = match scaling {
            Some((i, o)) => {
                if i.offset.len() != nj || o.offset.len() != no {
                    return Err(Error::Invalid(format!(
                        "a scaling for {} inputs and {} outputs, but the data set has {nj} and {no}",
                        i.offset.len(),
                        o.offset.len()
                    )));
                }
                if o.scale.iter().any(|&v| v != o.scale[0]) {
                    return Err(Error::Invalid(format!(
                        "the output scaling {:?} is not one common scale, so the loss would not be \
                         isotropic in metres",
                        o.scale
                    )));
                }
                (i.clone(), o.clone())
            }
            None => (
                Scaling {
                    offset: lo
                        .iter()
                        .zip(&hi)
                        .zip(encoding)
                        .map(|((a, b), e)| match e {
                            JointEncoding::Linear => 0.5 * (a + b),
                            JointEncoding::Periodic => 0.0,
                        })
                        .collect(),
                    scale: lo
                        .iter()
                        .zip(&hi)
                        .zip(encoding)
                        .map(|((a, b), e)| match e {
                            JointEncoding::Linear if b > a => 2.0 / (b - a),
                            _ => 1.0,
                        })
                        .collect(),
                },
                Scaling {
                    offset: mean,
                    scale: vec![sd; no],
                },
            ),
        };
        let enc = Encoder {
            encoding,
            offset: &input.offset,
            scale: &input.scale,
        };
        let nf = encoded_width(encoding);
        let take = |ids: &[usize]| Samples {
            u: ids
                .iter()
                .flat_map(|&i| {
                    let mut u = vec![0.0; nf];
                    enc.encode(data.joints_of(i), &mut u);
                    u
                })
                .collect(),
            z: ids
                .iter()
                .flat_map(|&i| {
                    data.positions_of(i)
                        .iter()
                        .enumerate()
                        .map(|(k, v)| (v - output.offset[k]) / output.scale[k])
                        .collect::<Vec<_>>()
                })
                .collect(),
            n_in: nf,
            n_out: no,
        };
        Ok(Prepared {
            train: take(tr),
            val: take(va),
            test: take(te),
            input,
            output,
            encoding: encoding.to_vec(),
        })
    }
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

/// Root mean square Euclidean point error (mm) from a sum of ½‖e‖² in network units.
fn rmse_mm(half_sq: f64, n: usize, n_out: usize, scale: f64) -> f64 {
    if n == 0 {
        return f64::NAN;
    }
    let points = (n_out / 3).max(1) as f64;
    (2.0 * half_sq / (n as f64 * points)).sqrt() * scale * 1e3
}

/// Sum of ½‖a_L − z‖² over a set (batched, in fixed chunks summed in order: deterministic).
pub fn half_squared_error(net: &Network, s: &Samples) -> f64 {
    let n = s.len();
    let parts: Vec<f64> = (0..n.div_ceil(SUM_CHUNK))
        .into_par_iter()
        .map_init(
            || net.batch_workspace(SUM_CHUNK),
            |ws, c| {
                let start = c * SUM_CHUNK;
                let len = SUM_CHUNK.min(n - start);
                net.batch_loss(ws, len, |i| (s.u(start + i), s.z(start + i)))
            },
        )
        .collect();
    parts.iter().sum()
}

/// Loss and its gradient over the samples `ids` of a set.
fn loss_and_gradient(net: &Network, s: &Samples, ids: &[usize]) -> (f64, Vec<f64>) {
    loss_and_gradient_toward(net, s, ids, |i| s.z(i))
}

/// Loss `Σ ½‖f − t‖²` and its gradient over the samples `ids`, with targets `target(i)`.
fn loss_and_gradient_toward<'s>(
    net: &Network,
    s: &'s Samples,
    ids: &[usize],
    target: impl Fn(usize) -> &'s [f64] + Sync,
) -> (f64, Vec<f64>) {
    let p = net.n_params();
    let parts: Vec<(f64, Vec<f64>)> = ids
        .par_chunks(SUM_CHUNK)
        .map_init(
            || net.batch_workspace(SUM_CHUNK),
            |ws, chunk| {
                let mut g = vec![0.0; p];
                let loss = net.batch_loss_and_gradient(
                    ws,
                    chunk.len(),
                    |i| (s.u(chunk[i]), target(chunk[i])),
                    &mut g,
                );
                (loss, g)
            },
        )
        .collect();
    let mut grad = vec![0.0; p];
    let mut loss = 0.0;
    for (l, g) in parts {
        loss += l;
        for (a, b) in grad.iter_mut().zip(&g) {
            *a += b;
        }
    }
    (loss, grad)
}

/// Outputs (network units) of every sample of a set at the network's weights, row-major.
fn outputs(net: &Network, s: &Samples) -> Vec<f64> {
    let m = s.n_out;
    let mut out = vec![0.0; s.len() * m];
    out.par_chunks_mut(SUM_CHUNK * m).enumerate().for_each_init(
        || net.batch_workspace(SUM_CHUNK),
        |ws, (c, dst)| {
            let start = c * SUM_CHUNK;
            net.batch_outputs(ws, dst.len() / m, |i| s.u(start + i), dst);
        },
    );
    out
}

/// Σᵢ Jᵢᵀ vᵢ over every sample of a set (Jᵢ: the outputs' Jacobian in the weights), from the
/// gradient of ½‖f − t‖² with targets t = f − v.
fn jacobian_transpose_times(net: &Network, s: &Samples, f: &[f64], v: &[f64]) -> Vec<f64> {
    let m = s.n_out;
    let targets: Vec<f64> = f.iter().zip(v).map(|(a, b)| a - b).collect();
    let all: Vec<usize> = (0..s.len()).collect();
    loss_and_gradient_toward(net, s, &all, |k| &targets[k * m..(k + 1) * m]).1
}

/// The second derivative of a network's outputs along a weight step δ, d²f(θ + tδ)/dt² at
/// t = 0, by a central difference of width `h`: one row of `n_out` values per sample, in network
/// units. The network is left at its weights θ. Geodesic acceleration (Transtrum & Sethna 2012)
/// carries this back through the damped normal equations.
///
/// Fails if `step` does not have one value per weight, or `h` is not positive and finite.
pub fn output_curvature(net: &mut Network, s: &Samples, step: &[f64], h: f64) -> Result<Vec<f64>> {
    if step.len() != net.n_params() {
        return Err(Error::Invalid(format!(
            "output_curvature: step has {} values for {} weights",
            step.len(),
            net.n_params()
        )));
    }
    if !(h.is_finite() && h > 0.0) {
        return Err(Error::Invalid(format!(
            "output_curvature: h = {h}, want a positive finite width"
        )));
    }
    if s.n_in != net.n_features()
        || s.n_out != net.n_outputs()
        || !s.u.len().is_multiple_of(s.n_in)
        || s.z.len() != s.len() * s.n_out
    {
        return Err(Error::Invalid(format!(
            "output_curvature: samples of {} inputs and {} outputs ({} and {} values) do not fit \
             a network of {} inputs and {} outputs",
            s.n_in,
            s.n_out,
            s.u.len(),
            s.z.len(),
            net.n_features(),
            net.n_outputs()
        )));
    }
    let theta = net.params();
    let f0 = outputs(net, s);
    Ok(curvature_along(net, s, &theta, &f0, step, h))
}

/// [`output_curvature`] from the outputs `f0` at `theta`, already computed.
fn curvature_along(
    net: &mut Network,
    s: &Samples,
    theta: &[f64],
    f0: &[f64],
    step: &[f64],
    h: f64,
) -> Vec<f64> {
    let at = |net: &mut Network, sign: f64| {
        let t: Vec<f64> = theta
            .iter()
            .zip(step)
            .map(|(a, d)| a + sign * h * d)
            .collect();
        net.set_params(&t);
        outputs(net, s)
    };
    let (fp, fm) = (at(net, 1.0), at(net, -1.0));
    net.set_params(theta);
    (0..f0.len())
        .map(|i| (fp[i] - 2.0 * f0[i] + fm[i]) / (h * h))
        .collect()
}

/// The geodesic acceleration of an LM step δ (Transtrum & Sethna 2012): with f'' the
/// second derivative of the outputs along δ (central difference, h = 0.1),
/// a = −(H + μD)⁻¹ Jᵀ f''. Leaves the network at `theta`. `None` if the solve fails.
fn geodesic_acceleration(
    net: &mut Network,
    s: &Samples,
    theta: &[f64],
    f0: &[f64],
    step: &[f64],
    llt: &faer::linalg::solvers::Llt<f64>,
) -> Option<Vec<f64>> {
    let second = curvature_along(net, s, theta, f0, step, 0.1);
    solve(llt, &jacobian_transpose_times(net, s, f0, &second))
}

/// Reused buffers of the JᵀJ accumulation.
#[derive(Default)]
struct CurvatureBuffers {
    jt: Vec<f64>,
    jt32: Vec<f32>,
    hess32: Option<Mat<f32>>,
}

/// Accumulate the lower triangle of JᵀJ over `ids` into `hess` (zeroed first). Returns the
/// useful flops per second of the matrix products.
fn accumulate_curvature(
    net: &Network,
    s: &Samples,
    ids: &[usize],
    hess: &mut Mat<f64>,
    bufs: &mut CurvatureBuffers,
    use_f32: bool,
) -> f64 {
    let p = net.n_params();
    let m = s.n_out;
    let cap = p * m * CURVATURE_CHUNK.min(ids.len());
    bufs.jt.resize(cap, 0.0);
    if use_f32 {
        bufs.jt32.resize(cap, 0.0);
        if bufs.hess32.as_ref().is_none_or(|h| h.nrows() != p) {
            bufs.hess32 = Some(Mat::zeros(p, p));
        }
    }
    hess.fill(0.0);
    let mut product_time = 0.0;
    let mut flops = 0.0;
    for chunk in ids.chunks(CURVATURE_CHUNK) {
        let rows = chunk.len() * m;
        bufs.jt[..p * rows]
            .par_chunks_mut(p * m)
            .zip(chunk.par_iter())
            .for_each_init(
                || net.workspace(),
                |ws, (dst, &i)| net.param_jacobian(ws, s.u(i), dst),
            );
        let t = Instant::now();
        if use_f32 {
            bufs.jt32[..p * rows]
                .par_chunks_mut(4096)
                .zip(bufs.jt[..p * rows].par_chunks(4096))
                .for_each(|(d, s)| d.iter_mut().zip(s).for_each(|(a, b)| *a = *b as f32));
            let jt = MatRef::from_column_major_slice(&bufs.jt32[..p * rows], p, rows);
            let h32 = bufs.hess32.as_mut().expect("allocated above");
            matmul(
                h32.as_mut(),
                BlockStructure::TriangularLower,
                Accum::Replace,
                jt,
                BlockStructure::Rectangular,
                jt.transpose(),
                BlockStructure::Rectangular,
                1.0f32,
                Par::rayon(0),
            );
            for j in 0..p {
                for i in j..p {
                    hess[(i, j)] += h32[(i, j)] as f64;
                }
            }
        } else {
            let jt = MatRef::from_column_major_slice(&bufs.jt[..p * rows], p, rows);
            matmul(
                hess.as_mut(),
                BlockStructure::TriangularLower,
                Accum::Add,
                jt,
                BlockStructure::Rectangular,
                jt.transpose(),
                BlockStructure::Rectangular,
                1.0,
                Par::rayon(0),
            );
        }
        product_time += t.elapsed().as_secs_f64();
        flops += (p * (p + 1)) as f64 * rows as f64;
    }
    flops / product_time.max(1e-12)
}

/// D_ii of the damping μD: 1 (Levenberg) or H_ii (Marquardt).
fn damping_weight(hess: &Mat<f64>, i: usize, damping: Damping) -> f64 {
    match damping {
        Damping::Levenberg => 1.0,
        Damping::Marquardt => hess[(i, i)].max(1e-12),
    }
}

/// Cholesky factor of H + μD (D = I or diag(H)) from H's lower triangle; `None` if not
/// positive definite.
fn damped_factor(
    hess: &Mat<f64>,
    mu: f64,
    damping: Damping,
) -> Option<faer::linalg::solvers::Llt<f64>> {
    let p = hess.nrows();
    let mut a = hess.clone();
    for i in 0..p {
        a[(i, i)] += mu * damping_weight(hess, i, damping);
    }
    a.as_ref().llt(Side::Lower).ok()
}

/// Decrease of the loss the Gauss–Newton model predicts for a step h with (H + μD)h = −g:
/// L(0) − L(h) = ½ hᵀ(μDh − g), positive for a positive definite H + μD.
fn predicted_decrease(
    hess: &Mat<f64>,
    mu: f64,
    damping: Damping,
    step: &[f64],
    grad: &[f64],
) -> f64 {
    (0..step.len())
        .map(|i| {
            let d = damping_weight(hess, i, damping);
            0.5 * step[i] * (mu * d * step[i] - grad[i])
        })
        .sum()
}

/// The step δ = −(H + μD)⁻¹ g from a factor.
fn solve(llt: &faer::linalg::solvers::Llt<f64>, grad: &[f64]) -> Option<Vec<f64>> {
    use faer::linalg::solvers::SolveCore;
    let p = grad.len();
    let mut rhs = Mat::from_fn(p, 1, |i, _| -grad[i]);
    llt.solve_in_place_with_conj(faer::Conj::No, rhs.as_mut());
    let d: Vec<f64> = (0..p).map(|i| rhs[(i, 0)]).collect();
    d.iter().all(|v| v.is_finite()).then_some(d)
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
        return Err(Error::Invalid(format!(
            "the network's input encoding [{}] is not the prepared data's [{}]",
            net.encoding
                .iter()
                .map(|e| e.name())
                .collect::<Vec<_>>()
                .join(", "),
            data.encoding
                .iter()
                .map(|e| e.name())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    net.input = data.input.clone();
    net.output = data.output.clone();
    net.set_params(&state.params);
    let scale = data.output.scale[0];
    let n_out = data.train.n_out;
    let rm =
        |net: &Network, s: &Samples| rmse_mm(half_squared_error(net, s), s.len(), n_out, scale);
    let all: Vec<usize> = (0..data.train.len()).collect();
    let (base_elapsed, run_start) = (state.elapsed_s, Instant::now());
    let elapsed = move || base_elapsed + run_start.elapsed().as_secs_f64();
    let (adam_total, lm_total) = match params.method {
        Method::Lm => (0, params.lm_epochs),
        Method::Adam => (params.adam_epochs, 0),
        Method::AdamLm => (params.adam_epochs, params.lm_epochs),
    };

    // Record the epoch, keep the best weights, decide whether to stop (before the observer
    // sees the state, so a checkpoint written there resumes to the same end).
    let mut finish_epoch = |net: &Network,
                            state: &mut TrainState,
                            phase: &str,
                            train_rmse: f64,
                            epoch_start: Instant,
                            gflops: Option<f64>|
     -> Result<()> {
        let val = if data.val.is_empty() {
            train_rmse
        } else {
            rm(net, &data.val)
        };
        let test = rm(net, &data.test);
        state.params = net.params();
        if val < state.best_val {
            state.best_val = val;
            state.best_params = state.params.clone();
            state.fails = 0;
        } else {
            state.fails += 1;
        }
        state.elapsed_s = elapsed();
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
        } else if state.adam_epochs_done >= adam_total && state.lm_epochs_done >= lm_total {
            state.stop_reason = "epoch limit".into();
            state.finished = true;
        }
        if !observer.epoch(net, state)? {
            state.stop_reason = "stopped by the observer".into();
            state.finished = true;
        }
        Ok(())
    };

    // Adam phase.
    while state.adam_epochs_done < adam_total && !state.finished {
        let t0 = Instant::now();
        let mut order = all.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
        rng.set_stream(1 + state.adam_epochs_done as u64);
        order.shuffle(&mut rng);
        // Cosine decay of the step size over the phase.
        let frac = state.adam_epochs_done as f64 / adam_total.max(1) as f64;
        let lr = params.adam_lr * (0.02 + 0.98 * 0.5 * (1.0 + (std::f64::consts::PI * frac).cos()));
        let (b1, b2, eps): (f64, f64, f64) = (0.9, 0.999, 1e-8);
        let mut theta = net.params();
        for batch in order.chunks(params.adam_batch.max(1)) {
            let (_, g) = loss_and_gradient(net, &data.train, batch);
            state.adam_t += 1;
            let t = state.adam_t as i32;
            let (c1, c2) = (1.0 - b1.powi(t), 1.0 - b2.powi(t));
            let inv = 1.0 / batch.len() as f64;
            for k in 0..theta.len() {
                let gk = g[k] * inv;
                state.adam_m[k] = b1 * state.adam_m[k] + (1.0 - b1) * gk;
                state.adam_v[k] = b2 * state.adam_v[k] + (1.0 - b2) * gk * gk;
                theta[k] -= lr * (state.adam_m[k] / c1) / ((state.adam_v[k] / c2).sqrt() + eps);
            }
            net.set_params(&theta);
        }
        state.adam_epochs_done += 1;
        let train_rmse = rm(net, &data.train);
        finish_epoch(net, state, "adam", train_rmse, t0, None)?;
    }

    // Levenberg–Marquardt phase.
    if state.lm_epochs_done == 0 && lm_total > 0 && params.method == Method::AdamLm {
        // Continue from the best Adam weights, with early stopping counted afresh.
        net.set_params(&state.best_params);
        state.fails = 0;
    }
    let p = net.n_params();
    let mut hess = Mat::<f64>::zeros(p, p);
    let mut bufs = CurvatureBuffers::default();
    while state.lm_epochs_done < lm_total && !state.finished {
        let t0 = Instant::now();
        let ids: Vec<usize> = match params.curvature_samples {
            Some(k) if k < all.len() => {
                let mut order = all.clone();
                let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
                rng.set_stream(1_000_000 + state.lm_epochs_done as u64);
                order.shuffle(&mut rng);
                order.truncate(k);
                order.sort_unstable();
                order
            }
            _ => all.clone(),
        };
        let gflops = accumulate_curvature(
            net,
            &data.train,
            &ids,
            &mut hess,
            &mut bufs,
            params.curvature_f32,
        ) * 1e-9;
        if ids.len() < all.len() {
            let f = all.len() as f64 / ids.len() as f64;
            for j in 0..p {
                for i in j..p {
                    hess[(i, j)] *= f;
                }
            }
        }
        // Several steps per curvature: the gradient is exact at every step, JᵀJ (the costly
        // part) is reused; each step must still lower the training loss.
        let mut factor: Option<(f64, faer::linalg::solvers::Llt<f64>)> = None;
        let mut accepted = None;
        for inner in 0..params.steps_per_curvature.max(1) {
            let (loss, grad) = loss_and_gradient(net, &data.train, &all);
            let theta = net.params();
            let f0 = params
                .geodesic_acceleration
                .then(|| outputs(net, &data.train));
            let mu_before = state.mu;
            let mut ok = false;
            let mut nu = 2.0;
            while state.mu <= params.mu_max {
                if factor.as_ref().map(|f| f.0) != Some(state.mu) {
                    factor = damped_factor(&hess, state.mu, params.damping).map(|l| (state.mu, l));
                }
                // δv solves (H + μD)δv = −g; the trial step is δv, plus ½a with the
                // geodesic acceleration.
                let mut step = factor
                    .as_ref()
                    .and_then(|(_, l)| solve(l, &grad))
                    .map(|v| (v.clone(), v));
                if let (Some(f0), Some((v, _)), Some((_, l))) = (&f0, &step, &factor) {
                    // Keep the acceleration only while it is small beside the step
                    // (2‖a‖/‖δv‖ ≤ 0.75, Transtrum & Sethna): else the quadratic model is
                    // poor here and the trial fails, as a rejected step.
                    let norm = |x: &[f64]| {
                        (0..x.len())
                            .map(|i| damping_weight(&hess, i, params.damping) * x[i] * x[i])
                            .sum::<f64>()
                            .sqrt()
                    };
                    step = geodesic_acceleration(net, &data.train, &theta, f0, v, l)
                        .filter(|a| 2.0 * norm(a) <= 0.75 * norm(v))
                        .map(|a| {
                            let full = v.iter().zip(&a).map(|(d, a)| d + 0.5 * a).collect();
                            (v.clone(), full)
                        });
                }
                if let Some((velocity, step)) = step {
                    let trial: Vec<f64> = theta.iter().zip(&step).map(|(a, b)| a + b).collect();
                    net.set_params(&trial);
                    let new_loss = half_squared_error(net, &data.train);
                    if new_loss < loss {
                        accepted = Some(new_loss);
                        state.mu *= match params.mu_update {
                            MuUpdate::Classic => params.mu_dec,
                            MuUpdate::GainRatio => {
                                let pred = predicted_decrease(
                                    &hess,
                                    state.mu,
                                    params.damping,
                                    &velocity,
                                    &grad,
                                );
                                let rho = (loss - new_loss) / pred;
                                (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3))
                            }
                        };
                        ok = true;
                        break;
                    }
                }
                match params.mu_update {
                    MuUpdate::Classic => state.mu *= params.mu_inc,
                    MuUpdate::GainRatio => {
                        state.mu *= nu;
                        nu *= 2.0;
                    }
                }
            }
            if !ok {
                net.set_params(&theta);
                if inner > 0 {
                    // The stale curvature stopped helping: keep the steps made, recompute it.
                    state.mu = mu_before;
                }
                break;
            }
        }
        state.lm_epochs_done += 1;
        let Some(new_loss) = accepted else {
            // The weights were restored to the epoch's start by the failed step.
            state.stop_reason = format!("damping reached mu_max {:e}", params.mu_max);
            state.finished = true;
            state.elapsed_s = elapsed();
            observer.epoch(net, state)?;
            break;
        };
        let train_rmse = rmse_mm(new_loss, data.train.len(), n_out, scale);
        finish_epoch(net, state, "lm", train_rmse, t0, Some(gflops))?;
    }
    if !state.finished {
        state.finished = true;
        state.stop_reason = "epoch limit".into();
    }
    net.set_params(&state.best_params);
    Ok(())
}
