//! The Adam phase of training: mini-batches in a seeded order, a cosine-decayed step size.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::loss::loss_and_gradient;
use super::{Prepared, TrainParams, TrainState};
use crate::schema::mlp::Network;

/// One Adam epoch over the training samples `all`, the moments kept in `state`.
pub(super) fn epoch(
    net: &mut Network,
    data: &Prepared,
    params: &TrainParams,
    state: &mut TrainState,
    all: &[usize],
    adam_total: usize,
) {
    let mut order = all.to_vec();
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
}
