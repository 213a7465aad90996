//! The paper's network, an MLP: a feed-forward net from joint angles to effector positions, with
//! input and output scaling, and its exact Jacobian dx/dq taken from the weights.
//!
//! `u = e(q)`, `a_0 = u`, `a_l = g_l(W_l a_{l-1} + b_l)`, `x = a_L * out.scale + out.offset`,
//! where the input encoding `e` takes each joint either linearly, `(q - in.offset) * in.scale`
//! (the paper's), or as `(sin q, cos q)` for a joint whose kinematics repeat every turn. The
//! Jacobian is `diag(out.scale) ∂a_L/∂u ∂u/∂q`, computed by reverse accumulation (one backward
//! pass per output, or one for Jᵀ·F).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

mod batch;
pub use self::batch::BatchWorkspace;

/// The transfer function `g` of a layer's units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `tanh h`, the paper's hidden units.
    Tanh,
    /// The logistic sigmoid `1 / (1 + e^-h)`.
    Logistic,
    /// `h` unchanged (the usual output layer).
    Linear,
    /// `sin h`: a unit of a serial chain's forward kinematics, which is a sum of sines of
    /// sums of joint angles (product-to-sum of the joint rotations).
    Sin,
}

impl Activation {
    /// The unit's output `g(h)` for the pre-activation `h`.
    #[inline]
    pub fn apply(self, h: f64) -> f64 {
        match self {
            Activation::Tanh => h.tanh(),
            Activation::Logistic => 1.0 / (1.0 + (-h).exp()),
            Activation::Linear => h,
            Activation::Sin => h.sin(),
        }
    }
    /// `(g(h), g'(h))`.
    #[inline]
    pub fn value_and_derivative(self, h: f64) -> (f64, f64) {
        match self {
            Activation::Tanh => {
                let a = h.tanh();
                (a, 1.0 - a * a)
            }
            Activation::Logistic => {
                let a = 1.0 / (1.0 + (-h).exp());
                (a, a * (1.0 - a))
            }
            Activation::Linear => (h, 1.0),
            Activation::Sin => h.sin_cos(),
        }
    }
    /// The activation named `s`: `tanh`, `logistic` (or `sigmoid`), `linear` or `sin`.
    pub fn parse(s: &str) -> Result<Activation> {
        match s {
            "tanh" => Ok(Activation::Tanh),
            "logistic" | "sigmoid" => Ok(Activation::Logistic),
            "linear" => Ok(Activation::Linear),
            "sin" => Ok(Activation::Sin),
            _ => Err(Error::Invalid(format!(
                "unknown activation '{s}' (tanh, logistic, linear, sin)"
            ))),
        }
    }
    /// The name [`Activation::parse`] reads and the schema file stores.
    pub fn name(self) -> &'static str {
        match self {
            Activation::Tanh => "tanh",
            Activation::Logistic => "logistic",
            Activation::Linear => "linear",
            Activation::Sin => "sin",
        }
    }
}

/// One fully connected layer: `a_l = g_l(W_l a_{l-1} + b_l)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    /// `outputs × inputs`.
    pub weights: DMatrix<f64>,
    /// `b_l`, one per unit.
    pub bias: DVector<f64>,
    /// `g_l`, the same for every unit of the layer.
    pub activation: Activation,
}

/// Per-coordinate affine map between raw and network units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scaling {
    /// Per coordinate, the offset in raw units (rad or m).
    pub offset: Vec<f64>,
    /// Per coordinate, the scale factor (network units per raw unit for an input, raw units per
    /// network unit for an output).
    pub scale: Vec<f64>,
}

impl Scaling {
    /// The identity scaling of `n` coordinates: offset 0, scale 1.
    pub fn identity(n: usize) -> Scaling {
        Scaling {
            offset: vec![0.0; n],
            scale: vec![1.0; n],
        }
    }
}

/// How one joint enters the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointEncoding {
    /// One input, `(q - offset) * scale` (the paper's).
    Linear,
    /// Two inputs, `(sin q, cos q)`: the forward kinematics of a revolute joint are periodic in
    /// its angle, so a joint that can turn a full circle (a continuous joint, or a range of 2π or
    /// more) is learnt once, not once per turn.
    Periodic,
}

impl JointEncoding {
    /// Network inputs this joint takes.
    pub fn width(self) -> usize {
        match self {
            JointEncoding::Linear => 1,
            JointEncoding::Periodic => 2,
        }
    }
    /// The name [`JointEncoding::parse`] reads and the schema file stores.
    pub fn name(self) -> &'static str {
        match self {
            JointEncoding::Linear => "linear",
            JointEncoding::Periodic => "periodic",
        }
    }
    /// The encoding named `s`: `linear` or `periodic`.
    pub fn parse(s: &str) -> Result<JointEncoding> {
        match s {
            "linear" => Ok(JointEncoding::Linear),
            "periodic" => Ok(JointEncoding::Periodic),
            _ => Err(Error::Invalid(format!(
                "unknown input encoding '{s}' (linear, periodic)"
            ))),
        }
    }
    /// Periodic for a revolute joint that can turn a full circle (range ≥ 2π), linear otherwise.
    pub fn for_range(revolute: bool, lo: f64, hi: f64) -> JointEncoding {
        if revolute && hi - lo >= std::f64::consts::TAU - 1e-9 {
            JointEncoding::Periodic
        } else {
            JointEncoding::Linear
        }
    }
}

/// The input encoding `u = e(q)` of [`Network`] and [`super::CompiledNetwork`], borrowed from
/// their fields (nothing allocated per evaluation).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Encoder<'a> {
    pub(crate) encoding: &'a [JointEncoding],
    pub(crate) offset: &'a [f64],
    pub(crate) scale: &'a [f64],
}

impl Encoder<'_> {
    #[inline]
    pub(crate) fn encode(&self, q: &[f64], u: &mut [f64]) {
        let mut at = 0;
        for (k, &e) in self.encoding.iter().enumerate() {
            match e {
                JointEncoding::Linear => u[at] = (q[k] - self.offset[k]) * self.scale[k],
                JointEncoding::Periodic => (u[at], u[at + 1]) = q[k].sin_cos(),
            }
            at += e.width();
        }
    }
    /// `out(k, ∂f/∂q_k)` for every joint k, from `g(i) = ∂f/∂u_i`.
    #[inline]
    pub(crate) fn gradient(
        &self,
        q: &[f64],
        g: impl Fn(usize) -> f64,
        mut out: impl FnMut(usize, f64),
    ) {
        let mut at = 0;
        for (k, &e) in self.encoding.iter().enumerate() {
            match e {
                JointEncoding::Linear => out(k, g(at) * self.scale[k]),
                JointEncoding::Periodic => {
                    let (s, c) = q[k].sin_cos();
                    out(k, g(at) * c - g(at + 1) * s)
                }
            }
            at += e.width();
        }
    }
}

/// Network inputs of an encoding.
pub fn encoded_width(encoding: &[JointEncoding]) -> usize {
    encoding.iter().map(|e| e.width()).sum()
}

/// A feed-forward network with scaling. Immutable during use; share it behind an `Arc`.
#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    /// The layers from input to output.
    pub layers: Vec<Layer>,
    /// How each joint enters (one per joint; all linear for the paper's network).
    pub encoding: Vec<JointEncoding>,
    /// Per joint, `u = (q - offset) * scale` for a linear joint; identity (unused) for a
    /// periodic one.
    pub input: Scaling,
    /// `x = a_L * scale + offset`.
    pub output: Scaling,
}

/// Scratch buffers of one network evaluation (activations and backward signals per layer).
#[derive(Debug, Clone)]
pub struct NetWorkspace {
    /// `acts[0]` is the scaled input, `acts[l]` the output of layer l.
    acts: Vec<DVector<f64>>,
    /// `ders[l]` = g'(h) of layer l's units at the last forward pass.
    ders: Vec<DVector<f64>>,
    /// Backward signal at the pre-activation of each layer.
    deltas: Vec<DVector<f64>>,
    grad_in: DVector<f64>,
    err: DVector<f64>,
}

impl NetWorkspace {
    /// Output of the last forward pass, in network units.
    pub fn output_normalized(&self) -> &[f64] {
        self.acts.last().expect("output").as_slice()
    }
}

/// The most weights and biases a network may have (0.8 GB of them).
pub const MAX_PARAMS: usize = 100_000_000;

impl Network {
    /// A network with the given layer sizes `[inputs, hidden..., outputs]`, weights drawn by
    /// Nguyen–Widrow-like scaled uniform initialisation from `seed`.
    pub fn new(sizes: &[usize], activations: &[Activation], seed: u64) -> Result<Network> {
        use rand::{RngExt, SeedableRng};
        if sizes.len() < 2 || activations.len() != sizes.len() - 1 {
            return Err(Error::Invalid(format!(
                "a network needs at least an input and an output size and one activation per layer; got sizes {sizes:?}, activations {activations:?}"
            )));
        }
        if sizes.contains(&0) {
            return Err(Error::Invalid(format!(
                "layer sizes {sizes:?} contain a zero"
            )));
        }
        // Checked before anything is allocated, in floating point so no product overflows.
        let weights: f64 = sizes
            .windows(2)
            .map(|w| (w[0] as f64 + 1.0) * w[1] as f64)
            .sum();
        if weights > MAX_PARAMS as f64 {
            return Err(Error::Invalid(format!(
                "layer sizes {sizes:?} make {weights:.3e} weights ({:.1} GiB); a network holds at \
                 most {MAX_PARAMS}",
                weights * 8.0 / f64::from(1u32 << 30)
            )));
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let layers = sizes
            .windows(2)
            .zip(activations)
            .map(|(w, &activation)| {
                let (nin, nout) = (w[0], w[1]);
                // Uniform in ±sqrt(3 / fan_in): unit-variance pre-activations for unit inputs.
                let r = (3.0 / nin as f64).sqrt();
                Layer {
                    weights: DMatrix::from_fn(nout, nin, |_, _| {
                        r * (2.0 * rng.random::<f64>() - 1.0)
                    }),
                    bias: DVector::from_fn(nout, |_, _| {
                        let u = 2.0 * rng.random::<f64>() - 1.0;
                        // Sin units get every phase, so both sines and cosines are there.
                        if activation == Activation::Sin {
                            std::f64::consts::PI * u
                        } else {
                            0.5 * r * u
                        }
                    }),
                    activation,
                }
            })
            .collect();
        Ok(Network {
            layers,
            encoding: vec![JointEncoding::Linear; sizes[0]],
            input: Scaling::identity(sizes[0]),
            output: Scaling::identity(*sizes.last().expect("two sizes")),
        })
    }

    /// A network of `sizes` `[network inputs, hidden..., outputs]` whose joints enter as
    /// `encoding` says (the network inputs must be [`encoded_width`] of it).
    pub fn with_encoding(
        sizes: &[usize],
        activations: &[Activation],
        encoding: &[JointEncoding],
        seed: u64,
    ) -> Result<Network> {
        let mut net = Network::new(sizes, activations, seed)?;
        if sizes[0] != encoded_width(encoding) {
            return Err(Error::Invalid(format!(
                "{} network inputs, but the encoding of {} joints takes {}",
                sizes[0],
                encoding.len(),
                encoded_width(encoding)
            )));
        }
        net.encoding = encoding.to_vec();
        net.input = Scaling::identity(encoding.len());
        Ok(net)
    }

    /// Joints (one per joint; the network may take more inputs, see [`JointEncoding`]).
    pub fn n_inputs(&self) -> usize {
        self.encoding.len()
    }
    /// Network inputs: the width of the first layer.
    pub fn n_features(&self) -> usize {
        self.layers[0].weights.ncols()
    }
    pub(crate) fn encoder(&self) -> Encoder<'_> {
        Encoder {
            encoding: &self.encoding,
            offset: &self.input.offset,
            scale: &self.input.scale,
        }
    }
    /// The network's inputs `u = e(q)` for joint vector `q`.
    pub fn encode(&self, q: &[f64], u: &mut [f64]) {
        self.encoder().encode(q, u)
    }
    /// Outputs: the width of the last layer, three per effector point.
    pub fn n_outputs(&self) -> usize {
        self.layers.last().expect("a layer").weights.nrows()
    }
    /// `[network inputs, hidden..., outputs]`.
    pub fn sizes(&self) -> Vec<usize> {
        std::iter::once(self.n_features())
            .chain(self.layers.iter().map(|l| l.weights.nrows()))
            .collect()
    }
    /// Number of trainable parameters (weights and biases).
    pub fn n_params(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.weights.len() + l.bias.len())
            .sum()
    }

    /// Check internal consistency (after loading from a file).
    pub fn validate(&self) -> Result<()> {
        if self.layers.is_empty() {
            return Err(Error::Invalid("network has no layer".into()));
        }
        for (i, w) in self.layers.windows(2).enumerate() {
            if w[1].weights.ncols() != w[0].weights.nrows() {
                return Err(Error::Invalid(format!(
                    "layer {} takes {} inputs but layer {i} gives {}",
                    i + 1,
                    w[1].weights.ncols(),
                    w[0].weights.nrows()
                )));
            }
        }
        for (i, l) in self.layers.iter().enumerate() {
            if l.bias.len() != l.weights.nrows() {
                return Err(Error::Invalid(format!(
                    "layer {i}: {} biases for {} units",
                    l.bias.len(),
                    l.weights.nrows()
                )));
            }
            if !l.weights.iter().chain(l.bias.iter()).all(|v| v.is_finite()) {
                return Err(Error::Invalid(format!("layer {i} has non-finite weights")));
            }
        }
        if encoded_width(&self.encoding) != self.n_features() {
            return Err(Error::Invalid(format!(
                "the input encoding of {} joints takes {} inputs, but the first layer has {}",
                self.encoding.len(),
                encoded_width(&self.encoding),
                self.n_features()
            )));
        }
        for (what, s, n) in [
            ("input", &self.input, self.n_inputs()),
            ("output", &self.output, self.n_outputs()),
        ] {
            if s.offset.len() != n || s.scale.len() != n {
                return Err(Error::Invalid(format!(
                    "{what} scaling has {}/{} values for {n} {what}s",
                    s.offset.len(),
                    s.scale.len()
                )));
            }
            if !s.offset.iter().chain(&s.scale).all(|v| v.is_finite()) || s.scale.contains(&0.0) {
                return Err(Error::Invalid(format!(
                    "{what} scaling must be finite with non-zero scales"
                )));
            }
        }
        Ok(())
    }

    /// Scratch buffers sized for this network, to reuse across evaluations.
    pub fn workspace(&self) -> NetWorkspace {
        let sizes = self.sizes();
        NetWorkspace {
            acts: sizes.iter().map(|&n| DVector::zeros(n)).collect(),
            ders: sizes[1..].iter().map(|&n| DVector::zeros(n)).collect(),
            deltas: sizes[1..].iter().map(|&n| DVector::zeros(n)).collect(),
            grad_in: DVector::zeros(sizes[0]),
            err: DVector::zeros(*sizes.last().expect("output size")),
        }
    }

    /// Parameters flattened: per layer, weights row by row, then biases.
    pub fn params(&self) -> Vec<f64> {
        let mut p = Vec::with_capacity(self.n_params());
        for l in &self.layers {
            for r in 0..l.weights.nrows() {
                p.extend(l.weights.row(r).iter());
            }
            p.extend(l.bias.iter());
        }
        p
    }

    /// Set every weight and bias from `p`, flattened as [`Network::params`] gives them; panics on a
    /// wrong length.
    pub fn set_params(&mut self, p: &[f64]) {
        assert_eq!(p.len(), self.n_params(), "parameter vector length");
        let mut k = 0;
        for l in &mut self.layers {
            let (nr, nc) = l.weights.shape();
            for r in 0..nr {
                for c in 0..nc {
                    l.weights[(r, c)] = p[k];
                    k += 1;
                }
            }
            for b in l.bias.iter_mut() {
                *b = p[k];
                k += 1;
            }
        }
    }

    /// Forward pass in network units from an already scaled input `u` (left in `ws.acts`).
    #[inline]
    fn forward_scaled(&self, ws: &mut NetWorkspace) {
        for (l, layer) in self.layers.iter().enumerate() {
            let (before, after) = ws.acts.split_at_mut(l + 1);
            let out = &mut after[0];
            out.copy_from(&layer.bias);
            out.gemv(1.0, &layer.weights, &before[l], 1.0);
            let act = layer.activation;
            if act == Activation::Linear {
                ws.ders[l].fill(1.0);
            } else {
                for (v, d) in out.iter_mut().zip(ws.ders[l].iter_mut()) {
                    (*v, *d) = act.value_and_derivative(*v);
                }
            }
        }
    }

    #[inline]
    fn load_input(&self, ws: &mut NetWorkspace, q: &[f64]) {
        self.encoder().encode(q, ws.acts[0].as_mut_slice());
    }

    /// `out[k] = ∂/∂q_k` from `ws.grad_in` (the gradient with respect to the network inputs).
    #[inline]
    fn joint_gradient(&self, ws: &NetWorkspace, q: &[f64], out: impl FnMut(usize, f64)) {
        self.encoder().gradient(q, |f| ws.grad_in[f], out);
    }

    /// Forward pass in network units: the scaled output `a_L` for a scaled input (training).
    pub fn forward_normalized<'w>(&self, ws: &'w mut NetWorkspace, u: &[f64]) -> &'w [f64] {
        ws.acts[0].as_mut_slice().copy_from_slice(u);
        self.forward_scaled(ws);
        ws.acts.last().expect("output").as_slice()
    }

    /// Effector positions for joint vector `q`.
    pub fn forward(&self, ws: &mut NetWorkspace, q: &[f64], x: &mut [f64]) {
        debug_assert_eq!(q.len(), self.n_inputs());
        self.load_input(ws, q);
        self.forward_scaled(ws);
        let a = ws.acts.last().expect("output");
        for (k, v) in x.iter_mut().enumerate() {
            *v = a[k] * self.output.scale[k] + self.output.offset[k];
        }
    }

    /// Backward pass after a forward pass: `ws.grad_in = (∂a_L/∂u)ᵀ seed` for a seed at the
    /// output (network units).
    #[inline]
    fn backward(&self, ws: &mut NetWorkspace, seed: impl Fn(usize) -> f64) {
        let nl = self.layers.len();
        {
            let g = &ws.ders[nl - 1];
            for (k, d) in ws.deltas[nl - 1].iter_mut().enumerate() {
                *d = seed(k) * g[k];
            }
        }
        for l in (1..nl).rev() {
            let (lo, hi) = ws.deltas.split_at_mut(l);
            let below = &mut lo[l - 1];
            below.gemv_tr(1.0, &self.layers[l].weights, &hi[0], 0.0);
            below.component_mul_assign(&ws.ders[l - 1]);
        }
        ws.grad_in
            .gemv_tr(1.0, &self.layers[0].weights, &ws.deltas[0], 0.0);
    }

    /// Positions `x` and the Jacobian dx/dq (`outputs × inputs`) at `q`.
    pub fn jacobian(
        &self,
        ws: &mut NetWorkspace,
        q: &[f64],
        x: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) {
        debug_assert_eq!(jac.shape(), (self.n_outputs(), self.n_inputs()));
        self.forward(ws, q, x);
        for k in 0..self.n_outputs() {
            self.backward(ws, |i| if i == k { 1.0 } else { 0.0 });
            let so = self.output.scale[k];
            self.joint_gradient(ws, q, |i, g| jac[(k, i)] = so * g);
        }
    }

    /// Positions for many joint vectors (row-major `samples × inputs` in, `samples × outputs`
    /// out), in parallel.
    pub fn forward_batch(&self, q: &[f64], x: &mut [f64]) {
        use rayon::prelude::*;
        let (ni, no) = (self.n_inputs(), self.n_outputs());
        assert_eq!(q.len() / ni, x.len() / no, "batch sizes");
        x.par_chunks_mut(no * 256)
            .zip(q.par_chunks(ni * 256))
            .for_each_init(
                || self.workspace(),
                |ws, (xs, qs)| {
                    for (xi, qi) in xs.chunks_exact_mut(no).zip(qs.chunks_exact(ni)) {
                        self.forward(ws, qi, xi);
                    }
                },
            );
    }

    /// Positions and Jacobians for many joint vectors; each Jacobian is `outputs × inputs`,
    /// row-major, one after the other in `jac`.
    pub fn jacobian_batch(&self, q: &[f64], x: &mut [f64], jac: &mut [f64]) {
        use rayon::prelude::*;
        let (ni, no) = (self.n_inputs(), self.n_outputs());
        let n = q.len() / ni;
        assert!(x.len() == n * no && jac.len() == n * no * ni, "batch sizes");
        x.par_chunks_mut(no)
            .zip(jac.par_chunks_mut(no * ni))
            .zip(q.par_chunks(ni))
            .for_each_init(
                || (self.workspace(), DMatrix::zeros(no, ni)),
                |(ws, j), ((xi, ji), qi)| {
                    self.jacobian(ws, qi, xi, j);
                    for r in 0..no {
                        for c in 0..ni {
                            ji[r * ni + c] = j[(r, c)];
                        }
                    }
                },
            );
    }

    /// Positions `x` and the vector–Jacobian product `torque = Jᵀ force` at `q`, without forming J.
    pub fn vjp(
        &self,
        ws: &mut NetWorkspace,
        q: &[f64],
        force: &[f64],
        x: &mut [f64],
        torque: &mut [f64],
    ) {
        self.forward(ws, q, x);
        let so = &self.output.scale;
        self.backward(ws, |k| force[k] * so[k]);
        self.joint_gradient(ws, q, |i, g| torque[i] = g);
    }

    /// Rows of ∂a_L/∂θ (network units) for a scaled input `u`, one row of `n_params` per output,
    /// written consecutively into `rows` (the output is left in the workspace). Used by
    /// Levenberg–Marquardt.
    pub fn param_jacobian(&self, ws: &mut NetWorkspace, u: &[f64], rows: &mut [f64]) {
        let p = self.n_params();
        debug_assert_eq!(rows.len(), p * self.n_outputs());
        ws.acts[0].as_mut_slice().copy_from_slice(u);
        self.forward_scaled(ws);
        for (k, row) in rows.chunks_exact_mut(p).enumerate() {
            self.backward(ws, |i| if i == k { 1.0 } else { 0.0 });
            self.write_param_grad(ws, row);
        }
    }

    /// Gradient of `½‖a_L − target‖²` with respect to θ, added to `grad`; returns the loss.
    pub fn accumulate_gradient(
        &self,
        ws: &mut NetWorkspace,
        u: &[f64],
        target: &[f64],
        grad: &mut [f64],
        scratch: &mut [f64],
    ) -> f64 {
        ws.acts[0].as_mut_slice().copy_from_slice(u);
        self.forward_scaled(ws);
        let mut loss = 0.0;
        let mut err = std::mem::take(&mut ws.err);
        for (k, e) in err.iter_mut().enumerate() {
            *e = ws.acts.last().expect("output")[k] - target[k];
            loss += 0.5 * *e * *e;
        }
        self.backward(ws, |k| err[k]);
        ws.err = err;
        self.write_param_grad(ws, scratch);
        for (g, s) in grad.iter_mut().zip(scratch.iter()) {
            *g += s;
        }
        loss
    }

    /// After `backward`: ∂/∂θ of the seeded output, in the `params()` layout.
    #[inline]
    fn write_param_grad(&self, ws: &NetWorkspace, row: &mut [f64]) {
        let mut k = 0;
        for (l, layer) in self.layers.iter().enumerate() {
            let d = &ws.deltas[l];
            let a = &ws.acts[l];
            let nin = a.len();
            for r in 0..layer.weights.nrows() {
                let dr = d[r];
                let dst = &mut row[k..k + nin];
                for (o, ai) in dst.iter_mut().zip(a.iter()) {
                    *o = dr * ai;
                }
                k += nin;
            }
            row[k..k + d.len()].copy_from_slice(d.as_slice());
            k += d.len();
        }
    }
}
