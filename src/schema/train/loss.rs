//! The training loss, its gradient and the outputs' curvature along a step, each summed over
//! fixed chunks in order (deterministic for a thread count).

use rayon::prelude::*;

use super::Samples;
use crate::error::{Error, Result};
use crate::schema::mlp::Network;

/// Samples per chunk of loss and gradient sums.
const SUM_CHUNK: usize = 512;

/// Root mean square Euclidean point error (mm) from a sum of ½‖e‖² in network units.
pub(super) fn rmse_mm(half_sq: f64, n: usize, n_out: usize, scale: f64) -> f64 {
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
pub(super) fn loss_and_gradient(net: &Network, s: &Samples, ids: &[usize]) -> (f64, Vec<f64>) {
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
pub(super) fn outputs(net: &Network, s: &Samples) -> Vec<f64> {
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
pub(super) fn jacobian_transpose_times(
    net: &Network,
    s: &Samples,
    f: &[f64],
    v: &[f64],
) -> Vec<f64> {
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
pub(super) fn curvature_along(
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
