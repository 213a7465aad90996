//! The Levenberg–Marquardt phase of training: JᵀJ accumulated in chunks, the damped normal
//! equations solved by Cholesky, μ searched until a step lowers the training loss.

use std::time::Instant;

use faer::linalg::matmul::triangular::{BlockStructure, matmul};
use faer::linalg::solvers::Llt;
use faer::{Accum, Mat, MatRef, Par, Side};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::loss::{
    curvature_along, half_squared_error, jacobian_transpose_times, loss_and_gradient, outputs,
};
use super::{Damping, MuUpdate, Prepared, Samples, TrainParams, TrainState};
use crate::schema::mlp::Network;

/// Samples per chunk of the JᵀJ accumulation (rows = chunk × outputs).
const CURVATURE_CHUNK: usize = 2048;

/// JᵀJ (lower triangle) and the buffers it is accumulated in, kept over the phase.
pub(super) struct Curvature {
    hess: Mat<f64>,
    bufs: CurvatureBuffers,
}

impl Curvature {
    pub(super) fn new(p: usize) -> Curvature {
        Curvature {
            hess: Mat::<f64>::zeros(p, p),
            bufs: CurvatureBuffers::default(),
        }
    }
}

/// One LM epoch: JᵀJ once, then up to `steps_per_curvature` accepted steps on it. Returns the
/// training loss after the last accepted step (`None`: none was, the weights are as they
/// were) and the rate of the JᵀJ accumulation (GFLOP/s).
pub(super) fn epoch(
    net: &mut Network,
    data: &Prepared,
    params: &TrainParams,
    state: &mut TrainState,
    all: &[usize],
    c: &mut Curvature,
) -> (Option<f64>, f64) {
    let ids = curvature_samples(params, state, all);
    let gflops = accumulate_curvature(
        net,
        &data.train,
        &ids,
        &mut c.hess,
        &mut c.bufs,
        params.curvature_f32,
    ) * 1e-9;
    let p = net.n_params();
    if ids.len() < all.len() {
        let f = all.len() as f64 / ids.len() as f64;
        for j in 0..p {
            for i in j..p {
                c.hess[(i, j)] *= f;
            }
        }
    }
    // Several steps per curvature: the gradient is exact at every step, JᵀJ (the costly
    // part) is reused; each step must still lower the training loss.
    let mut factor: Option<(f64, Llt<f64>)> = None;
    let mut accepted = None;
    for inner in 0..params.steps_per_curvature.max(1) {
        let (loss, grad) = loss_and_gradient(net, &data.train, all);
        let theta = net.params();
        let f0 = params
            .geodesic_acceleration
            .then(|| outputs(net, &data.train));
        let at = StepStart {
            theta: &theta,
            loss,
            grad: &grad,
            f0: f0.as_deref(),
        };
        let mu_before = state.mu;
        match damped_step(net, data, params, state, &c.hess, &mut factor, &at) {
            Some(new_loss) => accepted = Some(new_loss),
            None => {
                net.set_params(&theta);
                if inner > 0 {
                    // The stale curvature stopped helping: keep the steps made, recompute it.
                    state.mu = mu_before;
                }
                break;
            }
        }
    }
    (accepted, gflops)
}

/// The samples of this epoch's JᵀJ: a fresh seeded subset of `curvature_samples`, or all.
fn curvature_samples(params: &TrainParams, state: &TrainState, all: &[usize]) -> Vec<usize> {
    match params.curvature_samples {
        Some(k) if k < all.len() => {
            let mut order = all.to_vec();
            let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
            rng.set_stream(1_000_000 + state.lm_epochs_done as u64);
            order.shuffle(&mut rng);
            order.truncate(k);
            order.sort_unstable();
            order
        }
        _ => all.to_vec(),
    }
}

/// Where a step starts: the weights, the training loss and its gradient there, and (for the
/// geodesic acceleration) the outputs there.
struct StepStart<'a> {
    theta: &'a [f64],
    loss: f64,
    grad: &'a [f64],
    f0: Option<&'a [f64]>,
}

/// One LM step from `at`: μ raised until the damped step lowers the training loss, then
/// lowered as `mu_update` says. Returns the new loss, the network at the step; `None` once μ
/// passes `mu_max` (the network is then at some rejected trial).
fn damped_step(
    net: &mut Network,
    data: &Prepared,
    params: &TrainParams,
    state: &mut TrainState,
    hess: &Mat<f64>,
    factor: &mut Option<(f64, Llt<f64>)>,
    at: &StepStart,
) -> Option<f64> {
    let (theta, loss, grad) = (at.theta, at.loss, at.grad);
    let mut nu = 2.0;
    while state.mu <= params.mu_max {
        if factor.as_ref().map(|f| f.0) != Some(state.mu) {
            *factor = damped_factor(hess, state.mu, params.damping).map(|l| (state.mu, l));
        }
        let step = trial_step(net, &data.train, params, hess, factor.as_ref(), at);
        if let Some((velocity, step)) = step {
            let trial: Vec<f64> = theta.iter().zip(&step).map(|(a, b)| a + b).collect();
            net.set_params(&trial);
            let new_loss = half_squared_error(net, &data.train);
            if new_loss < loss {
                state.mu *= match params.mu_update {
                    MuUpdate::Classic => params.mu_dec,
                    MuUpdate::GainRatio => {
                        let pred =
                            predicted_decrease(hess, state.mu, params.damping, &velocity, grad);
                        let rho = (loss - new_loss) / pred;
                        (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3))
                    }
                };
                return Some(new_loss);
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
    None
}

/// The trial step at the factor's μ: (δv, δ) with δv solving (H + μD)δv = −g, and δ = δv, or
/// δv + ½a with the geodesic acceleration a (`f0`: the outputs at `theta`). `None` if the
/// factor or the solve failed, or the acceleration is too large to trust.
fn trial_step(
    net: &mut Network,
    train: &Samples,
    params: &TrainParams,
    hess: &Mat<f64>,
    factor: Option<&(f64, Llt<f64>)>,
    at: &StepStart,
) -> Option<(Vec<f64>, Vec<f64>)> {
    let (_, l) = factor?;
    let v = solve(l, at.grad)?;
    let Some(f0) = at.f0 else {
        return Some((v.clone(), v));
    };
    // Keep the acceleration only while it is small beside the step (2‖a‖/‖δv‖ ≤ 0.75,
    // Transtrum & Sethna): else the quadratic model is poor here and the trial fails, as a
    // rejected step.
    let norm = |x: &[f64]| {
        (0..x.len())
            .map(|i| damping_weight(hess, i, params.damping) * x[i] * x[i])
            .sum::<f64>()
            .sqrt()
    };
    geodesic_acceleration(net, train, at.theta, f0, &v, l)
        .filter(|a| 2.0 * norm(a) <= 0.75 * norm(&v))
        .map(|a| {
            let full = v.iter().zip(&a).map(|(d, a)| d + 0.5 * a).collect();
            (v.clone(), full)
        })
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
    llt: &Llt<f64>,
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
fn damped_factor(hess: &Mat<f64>, mu: f64, damping: Damping) -> Option<Llt<f64>> {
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
fn solve(llt: &Llt<f64>, grad: &[f64]) -> Option<Vec<f64>> {
    use faer::linalg::solvers::SolveCore;
    let p = grad.len();
    let mut rhs = Mat::from_fn(p, 1, |i, _| -grad[i]);
    llt.solve_in_place_with_conj(faer::Conj::No, rhs.as_mut());
    let d: Vec<f64> = (0..p).map(|i| rhs[(i, 0)]).collect();
    d.iter().all(|v| v.is_finite()).then_some(d)
}
