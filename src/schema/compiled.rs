//! A network's weights laid out for the relaxation's inner loop: positions and the full Jacobian
//! at one posture, with every output's backward pass done together.
//!
//! Each layer's weights are stored twice, column-major for the forward pass (`y += W[:, j] a_j`)
//! and row-major for the backward pass (`g += δ_a W[a, :]`), so both are unit-stride updates of
//! independent lanes the compiler vectorises; dot products in a fixed order would not be.

// Index loops over several parallel arrays read clearer than zipped iterators in these kernels.
#![allow(clippy::needless_range_loop)]

use super::mlp::{Activation, Encoder, JointEncoding, Network};

const LANES: usize = 4;

fn padded(n: usize) -> usize {
    n.div_ceil(LANES) * LANES
}

/// `out += w · a`, four lanes at a time (lengths are multiples of [`LANES`]).
#[inline(always)]
fn axpy(out: &mut [f64], w: &[f64], a: f64) {
    for (o, w) in out.chunks_exact_mut(LANES).zip(w.chunks_exact(LANES)) {
        for l in 0..LANES {
            o[l] = w[l].mul_add(a, o[l]);
        }
    }
}

#[derive(Debug, Clone)]
struct CLayer {
    /// Padded sizes (zero weights beyond the real units: padded units stay 0 forward and carry
    /// nothing backward).
    n_in: usize,
    n_out: usize,
    /// `n_in` columns of `n_out`.
    w_cols: Vec<f64>,
    /// For the backward pass: per block of four inputs, `n_out` groups of four weights
    /// (`W[a, 4b..4b+4]` for a = 0..n_out), so the inner loop streams through memory.
    w_panels: Vec<f64>,
    bias: Vec<f64>,
    activation: Activation,
}

/// Read-only copy of a [`Network`] for fast evaluation; build once, share freely.
#[derive(Debug, Clone)]
pub struct CompiledNetwork {
    layers: Vec<CLayer>,
    encoding: Vec<JointEncoding>,
    in_offset: Vec<f64>,
    in_scale: Vec<f64>,
    out_offset: Vec<f64>,
    out_scale: Vec<f64>,
    max_width: usize,
    /// Whether this CPU runs the AVX2 + FMA build of the kernels (checked once, at `new`).
    avx2: bool,
}

/// Scratch buffers of a [`CompiledNetwork`].
#[derive(Debug, Clone)]
pub struct CompiledWorkspace {
    /// Activations per layer (`acts[0]` = scaled input), padded.
    acts: Vec<Vec<f64>>,
    /// cos h of sin layers' units (the value does not give the derivative); empty otherwise.
    ders: Vec<Vec<f64>>,
    /// Backward signals for every output at once, unit-major: `delta[a * n_outputs + k]`.
    delta: Vec<f64>,
    delta_next: Vec<f64>,
}

/// tanh through one `exp_m1`: about twice as fast as `f64::tanh` here, and within a few ulps
/// of it.
#[inline(always)]
fn tanh_fast(h: f64) -> f64 {
    if h.abs() > 19.0 {
        return h.signum();
    }
    let t = (2.0 * h).exp_m1();
    t / (t + 2.0)
}

/// g'(h) of unit `a` of layer `l` after a forward pass.
#[inline(always)]
fn derivative(act: Activation, ws: &CompiledWorkspace, l: usize, a: usize) -> f64 {
    let v = ws.acts[l + 1][a];
    match act {
        Activation::Tanh => 1.0 - v * v,
        Activation::Logistic => v * (1.0 - v),
        Activation::Linear => 1.0,
        Activation::Sin => ws.ders[l][a],
    }
}

#[inline(always)]
fn activate(act: Activation, h: f64) -> f64 {
    match act {
        Activation::Tanh => tanh_fast(h),
        other => other.apply(h),
    }
}

impl CompiledNetwork {
    /// Lay out `net`'s weights for fast evaluation, padded to lanes of four; the network is
    /// unchanged.
    pub fn new(net: &Network) -> CompiledNetwork {
        let layers: Vec<CLayer> = net
            .layers
            .iter()
            .map(|l| {
                let (n_out, n_in) = l.weights.shape();
                let (po, pi) = (padded(n_out), padded(n_in));
                let mut w_cols = vec![0.0; po * pi];
                let mut w_panels = vec![0.0; po * pi];
                for a in 0..n_out {
                    for j in 0..n_in {
                        w_cols[j * po + a] = l.weights[(a, j)];
                        w_panels[(j / LANES) * po * LANES + a * LANES + j % LANES] =
                            l.weights[(a, j)];
                    }
                }
                let mut bias = vec![0.0; po];
                bias[..n_out].copy_from_slice(l.bias.as_slice());
                CLayer {
                    n_in: pi,
                    n_out: po,
                    w_cols,
                    w_panels,
                    bias,
                    activation: l.activation,
                }
            })
            .collect();
        let max_width = layers
            .iter()
            .map(|l| l.n_in.max(l.n_out))
            .max()
            .unwrap_or(0);
        CompiledNetwork {
            layers,
            encoding: net.encoding.clone(),
            in_offset: net.input.offset.clone(),
            in_scale: net.input.scale.clone(),
            out_offset: net.output.offset.clone(),
            out_scale: net.output.scale.clone(),
            max_width,
            avx2: has_avx2(),
        }
    }

    /// Joints (one per joint, whatever the encoding's width).
    pub fn n_inputs(&self) -> usize {
        self.in_scale.len()
    }

    /// Outputs: three per effector point.
    pub fn n_outputs(&self) -> usize {
        self.out_scale.len()
    }

    fn encoder(&self) -> Encoder<'_> {
        Encoder {
            encoding: &self.encoding,
            offset: &self.in_offset,
            scale: &self.in_scale,
        }
    }

    /// Scratch buffers sized for this network, to reuse across evaluations.
    pub fn workspace(&self) -> CompiledWorkspace {
        let mut acts = vec![vec![0.0; self.layers[0].n_in]];
        acts.extend(self.layers.iter().map(|l| vec![0.0; l.n_out]));
        let ders = self
            .layers
            .iter()
            .map(|l| match l.activation {
                Activation::Sin => vec![0.0; l.n_out],
                _ => Vec::new(),
            })
            .collect();
        CompiledWorkspace {
            acts,
            ders,
            delta: vec![0.0; self.n_outputs() * self.max_width],
            delta_next: vec![0.0; self.n_outputs() * self.max_width],
        }
    }

    /// Positions at `q` (raw output units).
    pub fn forward(&self, ws: &mut CompiledWorkspace, q: &[f64], x: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: the CPU was checked for AVX2 and FMA when the network was compiled.
            return unsafe { self.forward_avx2(ws, q, x) };
        }
        self.forward_impl(ws, q, x)
    }

    /// Positions and the Jacobian at `q`, `jac` row-major `outputs × inputs`.
    pub fn jacobian(&self, ws: &mut CompiledWorkspace, q: &[f64], x: &mut [f64], jac: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: as in `forward`.
            return unsafe { self.jacobian_avx2(ws, q, x, jac) };
        }
        self.jacobian_impl(ws, q, x, jac)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn forward_avx2(&self, ws: &mut CompiledWorkspace, q: &[f64], x: &mut [f64]) {
        self.forward_impl(ws, q, x)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn jacobian_avx2(
        &self,
        ws: &mut CompiledWorkspace,
        q: &[f64],
        x: &mut [f64],
        jac: &mut [f64],
    ) {
        self.jacobian_impl(ws, q, x, jac)
    }

    #[inline(always)]
    fn forward_impl(&self, ws: &mut CompiledWorkspace, q: &[f64], x: &mut [f64]) {
        self.encoder().encode(q, &mut ws.acts[0]);
        for (l, layer) in self.layers.iter().enumerate() {
            let (lo, hi) = ws.acts.split_at_mut(l + 1);
            let a_in = &lo[l];
            let out = &mut hi[0];
            #[cfg(target_arch = "x86_64")]
            if self.avx2 {
                // SAFETY: `avx2` was checked when the network was compiled.
                unsafe { forward_layer_avx2(layer, a_in, out) };
            } else {
                forward_layer(layer, a_in, out);
            }
            #[cfg(not(target_arch = "x86_64"))]
            forward_layer(layer, a_in, out);
            match layer.activation {
                Activation::Linear => {}
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `avx2` was checked when the network was compiled.
                Activation::Tanh if self.avx2 => unsafe { tanh_avx2(out) },
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `avx2` was checked when the network was compiled.
                Activation::Sin if self.avx2 => unsafe { sin_cos_avx2(out, &mut ws.ders[l]) },
                Activation::Sin => {
                    for (o, d) in out.iter_mut().zip(ws.ders[l].iter_mut()) {
                        (*o, *d) = o.sin_cos();
                    }
                }
                act => {
                    for o in out.iter_mut() {
                        *o = activate(act, *o);
                    }
                }
            }
        }
        let a = ws.acts.last().expect("output layer");
        for (k, v) in x.iter_mut().enumerate() {
            *v = a[k] * self.out_scale[k] + self.out_offset[k];
        }
    }

    #[inline(always)]
    fn jacobian_impl(&self, ws: &mut CompiledWorkspace, q: &[f64], x: &mut [f64], jac: &mut [f64]) {
        self.forward_impl(ws, q, x);
        let no = self.n_outputs();
        let nl = self.layers.len();
        // δ at the last pre-activation, one column per output.
        {
            let last = &self.layers[nl - 1];
            ws.delta[..last.n_out * no]
                .iter_mut()
                .for_each(|v| *v = 0.0);
            for k in 0..no {
                ws.delta[k * no + k] = derivative(last.activation, ws, nl - 1, k);
            }
        }
        for l in (0..nl).rev() {
            let layer = &self.layers[l];
            let (delta, next) = (&ws.delta[..layer.n_out * no], &mut ws.delta_next);
            match no {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `avx2` was checked when the network was compiled.
                3 if self.avx2 => unsafe { backward_layer3_avx2(layer, delta, next) },
                3 => backward_layer::<3>(layer, delta, next),
                6 => backward_layer::<6>(layer, delta, next),
                _ => backward_layer_any(layer, no, delta, next),
            }
            if l > 0 {
                let act = self.layers[l - 1].activation;
                for a in 0..self.layers[l - 1].n_out {
                    let g = derivative(act, ws, l - 1, a);
                    ws.delta_next[a * no..(a + 1) * no]
                        .iter_mut()
                        .for_each(|v| *v *= g);
                }
            }
            std::mem::swap(&mut ws.delta, &mut ws.delta_next);
        }
        let ni = self.n_inputs();
        let enc = self.encoder();
        for k in 0..no {
            let so = self.out_scale[k];
            enc.gradient(q, |f| ws.delta[f * no + k], |i, g| jac[k * ni + i] = so * g);
        }
    }
}

/// Pre-activations beyond which [`sin_cos_avx2`] hands a block to `f64::sin_cos` (its
/// two-term reduction by π/2 loses accuracy past about 1e5; trained networks stay far below).
const SIN_FAST_LIMIT: f64 = 1.0e5;

/// `v ← sin v`, `c ← cos v` (lengths a multiple of four), four lanes at a time: h = nπ/2 + r with
/// |r| ≤ π/4 (π/2 as a double-double, FMA), Taylor polynomials of degree 15 (sin) and 16 (cos),
/// whose truncation error is below 5e-17 there, then the quadrant n mod 4 swaps and signs them.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn sin_cos_avx2(v: &mut [f64], c: &mut [f64]) {
    use std::arch::x86_64::*;
    let pio2_hi = std::f64::consts::FRAC_PI_2;
    let pio2_lo = 6.123_233_995_736_766e-17;
    // (-1)^k / (2k+1)! for k = 7 down to 1, and (-1)^k / (2k)! for k = 8 down to 1.
    const S: [f64; 7] = [
        -1.0 / 1_307_674_368_000.0,
        1.0 / 6_227_020_800.0,
        -1.0 / 39_916_800.0,
        1.0 / 362_880.0,
        -1.0 / 5_040.0,
        1.0 / 120.0,
        -1.0 / 6.0,
    ];
    const C: [f64; 8] = [
        1.0 / 20_922_789_888_000.0,
        -1.0 / 87_178_291_200.0,
        1.0 / 479_001_600.0,
        -1.0 / 3_628_800.0,
        1.0 / 40_320.0,
        -1.0 / 720.0,
        1.0 / 24.0,
        -0.5,
    ];
    // Adding 1.5·2^52 leaves round(n) as an integer in the low mantissa bits.
    let shifter = 6_755_399_441_055_744.0;
    for (vc, cc) in v.chunks_exact_mut(LANES).zip(c.chunks_exact_mut(LANES)) {
        if vc.iter().any(|h| h.abs() > SIN_FAST_LIMIT) {
            for (h, c) in vc.iter_mut().zip(cc.iter_mut()) {
                (*h, *c) = h.sin_cos();
            }
            continue;
        }
        // SAFETY: `vc` and `cc` hold four f64 each.
        unsafe {
            let h = _mm256_loadu_pd(vc.as_ptr());
            let (n, r) = reduce(h, std::f64::consts::FRAC_2_PI, pio2_hi, pio2_lo);
            let r2 = _mm256_mul_pd(r, r);
            let ps = horner(r2, &S);
            // sin r = r + r·r²·p(r²)
            let sr = _mm256_fmadd_pd(_mm256_mul_pd(r, r2), ps, r);
            let pc = horner(r2, &C);
            // cos r = 1 + r²·p(r²)
            let cr = _mm256_fmadd_pd(r2, pc, _mm256_set1_pd(1.0));
            let q = _mm256_castpd_si256(_mm256_add_pd(n, _mm256_set1_pd(shifter)));
            let one = _mm256_set1_epi64x(1);
            let two = _mm256_set1_epi64x(2);
            // Odd quadrants swap sine and cosine.
            let swap = _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_and_si256(q, one), one));
            let s1 = _mm256_blendv_pd(sr, cr, swap);
            let c1 = _mm256_blendv_pd(cr, sr, swap);
            // sin is negative in quadrants 2, 3; cos in quadrants 1, 2: bit 1 of q and of q + 1
            // moved to the sign bit.
            let s_sign = _mm256_slli_epi64(_mm256_and_si256(q, two), 62);
            let c_sign = _mm256_slli_epi64(_mm256_and_si256(_mm256_add_epi64(q, one), two), 62);
            _mm256_storeu_pd(
                vc.as_mut_ptr(),
                _mm256_xor_pd(s1, _mm256_castsi256_pd(s_sign)),
            );
            _mm256_storeu_pd(
                cc.as_mut_ptr(),
                _mm256_xor_pd(c1, _mm256_castsi256_pd(c_sign)),
            );
        }
    }
}

/// tanh of every value in place (length a multiple of four), four lanes at a time: e = e^(2h)
/// by Cody–Waite reduction (2h = n ln 2 + r, |r| ≤ ln2/2) and a degree-13 Taylor polynomial
/// (relative error below 1e-16 on that interval), then tanh = (e − 1)/(e + 1). Absolute error is
/// a few 1e-16, like `f64::tanh` (relative precision is lower only where |tanh h| < 1e-8, which
/// no sum in a network notices).
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn tanh_avx2(v: &mut [f64]) {
    use std::arch::x86_64::*;
    // fdlibm's split of ln 2: the high part has trailing zero bits, so n·LN2_HI is exact.
    let ln2_hi = f64::from_bits(0x3fe6_2e42_fee0_0000);
    let ln2_lo = f64::from_bits(0x3dea_39ef_3579_3c76);
    // 1/k! for k = 13 down to 2.
    const C: [f64; 12] = [
        1.0 / 6_227_020_800.0,
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
    ];
    for chunk in v.chunks_exact_mut(LANES) {
        // SAFETY: `chunk` holds four f64.
        unsafe {
            let h = _mm256_loadu_pd(chunk.as_ptr());
            // Beyond |h| = 19, tanh is ±1 to the last bit.
            let x = _mm256_mul_pd(
                _mm256_set1_pd(2.0),
                _mm256_max_pd(
                    _mm256_min_pd(h, _mm256_set1_pd(19.0)),
                    _mm256_set1_pd(-19.0),
                ),
            );
            let (n, r) = reduce(x, std::f64::consts::LOG2_E, ln2_hi, ln2_lo);
            let p = horner(r, &C);
            // e^r = 1 + r + r² p(r)
            let er = _mm256_add_pd(
                _mm256_set1_pd(1.0),
                _mm256_fmadd_pd(_mm256_mul_pd(r, r), p, r),
            );
            // 2^n through the exponent bits (|n| ≤ 55, so n + 1023 is a valid exponent).
            let ni = _mm256_cvtpd_epi32(n);
            let bits = _mm256_slli_epi64(
                _mm256_add_epi64(_mm256_cvtepi32_epi64(ni), _mm256_set1_epi64x(1023)),
                52,
            );
            let e = _mm256_mul_pd(er, _mm256_castsi256_pd(bits));
            let t = _mm256_div_pd(
                _mm256_sub_pd(e, _mm256_set1_pd(1.0)),
                _mm256_add_pd(e, _mm256_set1_pd(1.0)),
            );
            _mm256_storeu_pd(chunk.as_mut_ptr(), t);
        }
    }
}

/// Cody–Waite reduction of four lanes by a constant k split in two doubles, `hi` + `lo` (`inv` =
/// 1/k): n = round(x/k) and r = x − n·hi − n·lo, more precise than x − n·k.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn reduce(
    x: std::arch::x86_64::__m256d,
    inv: f64,
    hi: f64,
    lo: f64,
) -> (std::arch::x86_64::__m256d, std::arch::x86_64::__m256d) {
    use std::arch::x86_64::*;
    let n = _mm256_round_pd(
        _mm256_mul_pd(x, _mm256_set1_pd(inv)),
        _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC,
    );
    let r = _mm256_fnmadd_pd(
        n,
        _mm256_set1_pd(lo),
        _mm256_fnmadd_pd(n, _mm256_set1_pd(hi), x),
    );
    (n, r)
}

/// The polynomial of coefficients `c` (highest degree first, at least one) at `x`, four lanes, by
/// Horner's rule with fused multiply-adds.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn horner(x: std::arch::x86_64::__m256d, c: &[f64]) -> std::arch::x86_64::__m256d {
    use std::arch::x86_64::*;
    let mut p = _mm256_set1_pd(c[0]);
    for k in &c[1..] {
        p = _mm256_fmadd_pd(p, x, _mm256_set1_pd(*k));
    }
    p
}

/// `out = W a + b`.
#[inline(always)]
fn forward_layer(layer: &CLayer, a_in: &[f64], out: &mut [f64]) {
    out.copy_from_slice(&layer.bias);
    for (j, &aj) in a_in.iter().enumerate() {
        axpy(
            out,
            &layer.w_cols[j * layer.n_out..(j + 1) * layer.n_out],
            aj,
        );
    }
}

/// [`forward_layer`] with AVX2 + FMA intrinsics, four outputs at a time.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn forward_layer_avx2(layer: &CLayer, a_in: &[f64], out: &mut [f64]) {
    use std::arch::x86_64::*;
    let (n_in, n_out) = (layer.n_in, layer.n_out);
    assert!(a_in.len() >= n_in && out.len() >= n_out && layer.bias.len() >= n_out);
    assert!(layer.w_cols.len() >= n_in * n_out);
    let w = layer.w_cols.as_ptr();
    let mut c = 0;
    // Four independent sums at a time hide the FMA latency.
    while c + 4 * LANES <= n_out {
        // SAFETY: c + 16 ≤ n_out and j·n_out + c + 16 ≤ n_in·n_out (asserted).
        unsafe {
            let b = layer.bias.as_ptr().add(c);
            let (mut s0, mut s1, mut s2, mut s3) = (
                _mm256_loadu_pd(b),
                _mm256_loadu_pd(b.add(4)),
                _mm256_loadu_pd(b.add(8)),
                _mm256_loadu_pd(b.add(12)),
            );
            for (j, aj) in a_in[..n_in].iter().enumerate() {
                let p = w.add(j * n_out + c);
                let av = _mm256_set1_pd(*aj);
                s0 = _mm256_fmadd_pd(_mm256_loadu_pd(p), av, s0);
                s1 = _mm256_fmadd_pd(_mm256_loadu_pd(p.add(4)), av, s1);
                s2 = _mm256_fmadd_pd(_mm256_loadu_pd(p.add(8)), av, s2);
                s3 = _mm256_fmadd_pd(_mm256_loadu_pd(p.add(12)), av, s3);
            }
            let o = out.as_mut_ptr().add(c);
            _mm256_storeu_pd(o, s0);
            _mm256_storeu_pd(o.add(4), s1);
            _mm256_storeu_pd(o.add(8), s2);
            _mm256_storeu_pd(o.add(12), s3);
        }
        c += 4 * LANES;
    }
    while c < n_out {
        // SAFETY: c + 4 ≤ n_out (padded sizes) and j·n_out + c + 4 ≤ n_in·n_out (asserted).
        unsafe {
            let mut acc = _mm256_loadu_pd(layer.bias.as_ptr().add(c));
            for (j, aj) in a_in[..n_in].iter().enumerate() {
                let wv = _mm256_loadu_pd(w.add(j * n_out + c));
                acc = _mm256_fmadd_pd(wv, _mm256_set1_pd(*aj), acc);
            }
            _mm256_storeu_pd(out.as_mut_ptr().add(c), acc);
        }
        c += LANES;
    }
}

/// `next[i, k] = Σ_a delta[a, k] W[a, i]` for NO outputs, four inputs at a time with the sums in
/// registers.
#[inline(always)]
fn backward_layer<const NO: usize>(layer: &CLayer, delta: &[f64], next: &mut [f64]) {
    let block = layer.n_out * LANES;
    for (b, panel) in layer.w_panels.chunks_exact(block).enumerate() {
        let mut acc = [[0.0f64; LANES]; NO];
        for (w, d) in panel.chunks_exact(LANES).zip(delta.chunks_exact(NO)) {
            for k in 0..NO {
                for l in 0..LANES {
                    acc[k][l] = w[l].mul_add(d[k], acc[k][l]);
                }
            }
        }
        for l in 0..LANES {
            for k in 0..NO {
                next[(b * LANES + l) * NO + k] = acc[k][l];
            }
        }
    }
}

/// The NO = 3 case with AVX2 + FMA intrinsics (the compiler does not vectorise the portable
/// form: it keeps twelve scalar sums).
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn backward_layer3_avx2(layer: &CLayer, delta: &[f64], next: &mut [f64]) {
    use std::arch::x86_64::*;
    let block = layer.n_out * LANES;
    assert!(delta.len() >= 3 * layer.n_out && next.len() >= 3 * layer.n_in);
    assert_eq!(layer.w_panels.len(), block * (layer.n_in / LANES));
    let nb = layer.n_in / LANES;
    let store = |next: &mut [f64], b: usize, v: [__m256d; 3]| {
        let mut out = [[0.0f64; LANES]; 3];
        // SAFETY: each `out[k]` holds four f64.
        unsafe {
            for k in 0..3 {
                _mm256_storeu_pd(out[k].as_mut_ptr(), v[k]);
            }
        }
        for l in 0..LANES {
            for (k, o) in out.iter().enumerate() {
                next[(b * LANES + l) * 3 + k] = o[l];
            }
        }
    };
    let mut b = 0;
    // Two input blocks at a time: six independent sums hide the FMA latency.
    while b + 1 < nb {
        // SAFETY: panels b and b+1 exist (b + 1 < nb); `delta` has 3·n_out values (asserted).
        unsafe {
            let p0 = layer.w_panels.as_ptr().add(b * block);
            let p1 = p0.add(block);
            let z = _mm256_setzero_pd();
            let (mut a0, mut a1, mut a2, mut c0, mut c1, mut c2) = (z, z, z, z, z, z);
            for a in 0..layer.n_out {
                let w0 = _mm256_loadu_pd(p0.add(a * LANES));
                let w1 = _mm256_loadu_pd(p1.add(a * LANES));
                let d = delta.as_ptr().add(3 * a);
                let (d0, d1, d2) = (
                    _mm256_broadcast_sd(&*d),
                    _mm256_broadcast_sd(&*d.add(1)),
                    _mm256_broadcast_sd(&*d.add(2)),
                );
                a0 = _mm256_fmadd_pd(w0, d0, a0);
                a1 = _mm256_fmadd_pd(w0, d1, a1);
                a2 = _mm256_fmadd_pd(w0, d2, a2);
                c0 = _mm256_fmadd_pd(w1, d0, c0);
                c1 = _mm256_fmadd_pd(w1, d1, c1);
                c2 = _mm256_fmadd_pd(w1, d2, c2);
            }
            store(next, b, [a0, a1, a2]);
            store(next, b + 1, [c0, c1, c2]);
        }
        b += 2;
    }
    if b < nb {
        // SAFETY: panel b exists; `delta` has 3·n_out values (asserted).
        unsafe {
            let p0 = layer.w_panels.as_ptr().add(b * block);
            let z = _mm256_setzero_pd();
            let (mut a0, mut a1, mut a2) = (z, z, z);
            for a in 0..layer.n_out {
                let w0 = _mm256_loadu_pd(p0.add(a * LANES));
                let d = delta.as_ptr().add(3 * a);
                a0 = _mm256_fmadd_pd(w0, _mm256_broadcast_sd(&*d), a0);
                a1 = _mm256_fmadd_pd(w0, _mm256_broadcast_sd(&*d.add(1)), a1);
                a2 = _mm256_fmadd_pd(w0, _mm256_broadcast_sd(&*d.add(2)), a2);
            }
            store(next, b, [a0, a1, a2]);
        }
    }
}

fn backward_layer_any(layer: &CLayer, no: usize, delta: &[f64], next: &mut [f64]) {
    let block = layer.n_out * LANES;
    next[..layer.n_in * no].iter_mut().for_each(|v| *v = 0.0);
    for (b, panel) in layer.w_panels.chunks_exact(block).enumerate() {
        for (w, d) in panel.chunks_exact(LANES).zip(delta.chunks_exact(no)) {
            for l in 0..LANES {
                for k in 0..no {
                    next[(b * LANES + l) * no + k] += w[l] * d[k];
                }
            }
        }
    }
}

fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
