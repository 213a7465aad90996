//! Batched passes of the network, one row per sample: the loss, the outputs and the weight
//! gradient of a batch as matrix products (training's inner loop).

use nalgebra::DMatrix;

use super::*;

/// Scratch of a batched pass: one row per sample, so per layer `A_{l+1} = g(A_l W_lᵀ + b)`
/// and the weight gradient `Δ_lᵀ A_l` are matrix products (training's loss and gradient).
#[derive(Debug, Clone)]
pub struct BatchWorkspace {
    /// `acts[0]` the scaled inputs, `acts[l]` the output of layer l, `batch × units`.
    acts: Vec<DMatrix<f64>>,
    /// g'(h) of every unit, like `acts[1..]`.
    ders: Vec<DMatrix<f64>>,
    deltas: Vec<DMatrix<f64>>,
    /// `W_lᵀ`, refreshed at every pass (the weights change between calls).
    wt: Vec<DMatrix<f64>>,
    grad_w: Vec<DMatrix<f64>>,
}

impl Network {
    /// Workspace for batches of up to `batch` samples.
    pub fn batch_workspace(&self, batch: usize) -> BatchWorkspace {
        let sizes = self.sizes();
        BatchWorkspace {
            acts: sizes.iter().map(|&n| DMatrix::zeros(batch, n)).collect(),
            ders: sizes[1..]
                .iter()
                .map(|&n| DMatrix::zeros(batch, n))
                .collect(),
            deltas: sizes[1..]
                .iter()
                .map(|&n| DMatrix::zeros(batch, n))
                .collect(),
            wt: self.layers.iter().map(|l| l.weights.transpose()).collect(),
            grad_w: self
                .layers
                .iter()
                .map(|l| DMatrix::zeros(l.weights.nrows(), l.weights.ncols()))
                .collect(),
        }
    }

    /// Batched forward pass in network units over samples `0..n`, `sample(i)` giving the
    /// scaled input and the target of sample i; returns `Σ ½‖a_L − z‖²` and leaves
    /// `a_L − z` in the last layer's delta rows.
    fn forward_rows<'s>(
        &self,
        ws: &mut BatchWorkspace,
        n: usize,
        sample: &impl Fn(usize) -> (&'s [f64], &'s [f64]),
    ) -> f64 {
        if ws.acts[0].nrows() != n {
            *ws = self.batch_workspace(n);
        }
        for (l, layer) in self.layers.iter().enumerate() {
            layer.weights.transpose_to(&mut ws.wt[l]);
        }
        for i in 0..n {
            for (k, v) in sample(i).0.iter().enumerate() {
                ws.acts[0][(i, k)] = *v;
            }
        }
        for (l, layer) in self.layers.iter().enumerate() {
            let (lo, hi) = ws.acts.split_at_mut(l + 1);
            let out = &mut hi[0];
            out.gemm(1.0, &lo[l], &ws.wt[l], 0.0);
            let act = layer.activation;
            for (j, (mut col, mut der)) in out
                .column_iter_mut()
                .zip(ws.ders[l].column_iter_mut())
                .enumerate()
            {
                let b = layer.bias[j];
                if act == Activation::Linear {
                    col.apply(|v| *v += b);
                } else {
                    for (v, d) in col.iter_mut().zip(der.iter_mut()) {
                        (*v, *d) = act.value_and_derivative(*v + b);
                    }
                }
            }
        }
        let nl = self.layers.len();
        let mut loss = 0.0;
        let last = &ws.acts[nl];
        let err = &mut ws.deltas[nl - 1];
        for i in 0..n {
            for (k, z) in sample(i).1.iter().enumerate() {
                let e = last[(i, k)] - z;
                err[(i, k)] = e;
                loss += 0.5 * e * e;
            }
        }
        loss
    }

    /// `Σ ½‖a_L − z‖²` over samples `0..n` (network units), batched.
    pub fn batch_loss<'s>(
        &self,
        ws: &mut BatchWorkspace,
        n: usize,
        sample: impl Fn(usize) -> (&'s [f64], &'s [f64]),
    ) -> f64 {
        self.forward_rows(ws, n, &sample)
    }

    /// Outputs `a_L` (network units) of samples `0..n`, `input(i)` giving the scaled input of
    /// sample i, written row by row into `out`.
    pub fn batch_outputs<'s>(
        &self,
        ws: &mut BatchWorkspace,
        n: usize,
        input: impl Fn(usize) -> &'s [f64],
        out: &mut [f64],
    ) {
        let m = self.n_outputs();
        let zero = vec![0.0; m];
        self.forward_rows(ws, n, &|i| (input(i), &zero[..]));
        let last = &ws.acts[self.layers.len()];
        for i in 0..n {
            for k in 0..m {
                out[i * m + k] = last[(i, k)];
            }
        }
    }

    /// Like [`Network::accumulate_gradient`] for samples `0..n` at once: adds the gradient of
    /// `Σ ½‖a_L − z‖²` (the `params()` layout) to `grad`, returns the loss.
    pub fn batch_loss_and_gradient<'s>(
        &self,
        ws: &mut BatchWorkspace,
        n: usize,
        sample: impl Fn(usize) -> (&'s [f64], &'s [f64]),
        grad: &mut [f64],
    ) -> f64 {
        let loss = self.forward_rows(ws, n, &sample);
        let nl = self.layers.len();
        for l in (0..nl).rev() {
            if self.layers[l].activation != Activation::Linear {
                ws.deltas[l].component_mul_assign(&ws.ders[l]);
            }
            if l > 0 {
                let (lo, hi) = ws.deltas.split_at_mut(l);
                lo[l - 1].gemm(1.0, &hi[0], &self.layers[l].weights, 0.0);
            }
            ws.grad_w[l].gemm_tr(1.0, &ws.deltas[l], &ws.acts[l], 0.0);
        }
        let mut k = 0;
        for (l, layer) in self.layers.iter().enumerate() {
            let (nr, nc) = layer.weights.shape();
            let gw = &ws.grad_w[l];
            for r in 0..nr {
                for c in 0..nc {
                    grad[k + c] += gw[(r, c)];
                }
                k += nc;
            }
            for (r, col) in ws.deltas[l].column_iter().enumerate() {
                grad[k + r] += col.sum();
            }
            k += nr;
        }
        loss
    }
}
