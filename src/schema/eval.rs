//! Accuracy of a schema against the true body: error statistics in mm.

use serde::{Deserialize, Serialize};

use rayon::prelude::*;

use super::file::{Schema, SchemaMap};
use crate::babble::{Aabb, BabbleParams, babble};
use crate::error::Result;
use crate::kinematics::{Chain, Side, TwoArms};

/// Errors of predicted against true positions, in mm.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ErrorStats {
    /// Points compared: samples × points per sample.
    pub samples: usize,
    /// Root mean square of the Euclidean error of each point.
    pub rmse_mm: f64,
    /// Root mean square over all coordinates (what MATLAB's `mse` gives): `rmse_mm / sqrt(3)`.
    pub rmse_per_coordinate_mm: f64,
    /// Mean Euclidean error of a point.
    pub mean_mm: f64,
    /// Standard deviation of the Euclidean error.
    pub std_mm: f64,
    /// Largest Euclidean error of a point.
    pub max_mm: f64,
    /// Per axis (x, y, z): root mean square and standard deviation of the signed error.
    pub axis_rmse_mm: [f64; 3],
    /// Standard deviation of the signed error along x, y, z.
    pub axis_std_mm: [f64; 3],
}

impl ErrorStats {
    /// [`ErrorStats::from_positions`] at the first point alone of samples `m` values wide
    /// (the effector, beside markers that are only seen to learn it).
    pub fn from_first_points(pred: &[f64], truth: &[f64], m: usize) -> ErrorStats {
        let first =
            |x: &[f64]| -> Vec<f64> { x.chunks_exact(m).flat_map(|r| &r[..3]).copied().collect() };
        ErrorStats::from_positions(&first(pred), &first(truth))
    }

    /// From predicted and true positions, `3·points` values per sample, row-major (m).
    pub fn from_positions(pred: &[f64], truth: &[f64]) -> ErrorStats {
        assert_eq!(pred.len(), truth.len());
        let n = pred.len() / 3;
        let mut sq = 0.0;
        let mut sum = 0.0;
        let mut max: f64 = 0.0;
        let mut ax_sq = [0.0; 3];
        let mut ax_sum = [0.0; 3];
        for (p, t) in pred.chunks_exact(3).zip(truth.chunks_exact(3)) {
            let mut e2 = 0.0;
            for k in 0..3 {
                let e = (p[k] - t[k]) * 1e3;
                e2 += e * e;
                ax_sq[k] += e * e;
                ax_sum[k] += e;
            }
            sq += e2;
            let d = e2.sqrt();
            sum += d;
            max = max.max(d);
        }
        let nf = n.max(1) as f64;
        let mean = sum / nf;
        let rmse = (sq / nf).sqrt();
        let std = (sq / nf - mean * mean).max(0.0).sqrt();
        let axis_rmse = ax_sq.map(|s| (s / nf).sqrt());
        let mut axis_std = [0.0; 3];
        for k in 0..3 {
            let m = ax_sum[k] / nf;
            axis_std[k] = (ax_sq[k] / nf - m * m).max(0.0).sqrt();
        }
        ErrorStats {
            samples: n,
            rmse_mm: rmse,
            rmse_per_coordinate_mm: rmse / 3f64.sqrt(),
            mean_mm: mean,
            std_mm: std,
            max_mm: max,
            axis_rmse_mm: axis_rmse,
            axis_std_mm: axis_std,
        }
    }
}

/// A chain schema's positions at every posture of `q` (row-major).
pub fn predict_chain(s: &crate::schema::ChainSchema, q: &[f64]) -> Vec<f64> {
    let (n, m) = (s.dof(), s.n_outputs());
    let mut ws = s.workspace();
    let mut out = vec![0.0; q.len() / n * m];
    for (q, x) in q.chunks_exact(n).zip(out.chunks_exact_mut(m)) {
        s.forward(&mut ws, q, x);
    }
    out
}

/// Predict every sample's positions with the schema (in its output unit).
pub fn predict(schema: &Schema, q: &[f64]) -> Vec<f64> {
    let (n, m) = (schema.n_inputs(), schema.n_outputs());
    let mut out = vec![0.0; q.len() / n * m];
    match &schema.map {
        SchemaMap::Mlp(net) => net.forward_batch(q, &mut out),
        SchemaMap::Chain(c) => forward_par(
            q,
            &mut out,
            n,
            m,
            || c.workspace(),
            |ws, qi, x| c.forward(ws, qi, x),
        ),
        SchemaMap::Hybrid(h) => forward_par(
            q,
            &mut out,
            n,
            m,
            || h.workspace(),
            |ws, qi, x| h.forward(ws, qi, x),
        ),
    }
    out
}

/// Every posture of `q` (`n` values each) through `forward` into `m` values of `out`, in
/// parallel blocks of 256 postures, each block with its own workspace from `workspace`.
fn forward_par<W>(
    q: &[f64],
    out: &mut [f64],
    n: usize,
    m: usize,
    workspace: impl Fn() -> W + Sync,
    forward: impl Fn(&mut W, &[f64], &mut [f64]) + Sync,
) {
    out.par_chunks_mut(256 * m)
        .zip(q.par_chunks(256 * n))
        .for_each(|(o, qs)| {
            let mut ws = workspace();
            for (x, qi) in o.chunks_exact_mut(m).zip(qs.chunks_exact(n)) {
                forward(&mut ws, qi, x);
            }
        });
}

/// Accuracy on `samples` fresh postures of the true body (uniform in the limits, or in the joint
/// ranges the schema's training data was babbled in; kept inside `workspace` if given; seeded).
pub fn evaluate(
    schema: &Schema,
    chain: &Chain,
    samples: usize,
    seed: u64,
    workspace: Option<Aabb>,
) -> Result<ErrorStats> {
    schema.check_chain(chain)?;
    let data = babble(
        chain,
        &BabbleParams {
            samples,
            seed,
            workspace,
            ranges: training_ranges(schema),
            ..BabbleParams::default()
        },
    )?;
    Ok(ErrorStats::from_positions(
        &predict(schema, &data.q),
        &data.x,
    ))
}

/// The joint ranges a schema's training data was babbled in, if narrower than the limits.
pub fn training_ranges(schema: &Schema) -> Option<Vec<crate::kinematics::Limits>> {
    schema.meta.training.joint_ranges().map(<[_]>::to_vec)
}

/// The box a schema's training data was kept to, as an [`Aabb`] in metres; `None` for a schema
/// learnt over the whole range.
pub fn training_box(schema: &Schema) -> Result<Option<Aabb>> {
    training_box_mm(schema)
        .map(|b| {
            Aabb::new(
                [b[0] * 1e-3, b[2] * 1e-3, b[4] * 1e-3],
                [b[1] * 1e-3, b[3] * 1e-3, b[5] * 1e-3],
            )
        })
        .transpose()
}

/// How far outside the training box a point may lie and still be trusted (mm).
pub const MARGIN_MM: f64 = 10.0;

/// A box [x_min, x_max, y_min, y_max, z_min, z_max] (mm).
pub type Box6 = [f64; 6];

/// `x` (mm) lies inside `b` widened by [`MARGIN_MM`] (always, without a box).
pub fn within(b: &Option<Box6>, x: [f64; 3]) -> bool {
    b.is_none_or(|b| {
        (0..3).all(|k| x[k] >= b[2 * k] - MARGIN_MM && x[k] <= b[2 * k + 1] + MARGIN_MM)
    })
}

/// The learnt volumes (mm) of the right and left hands of `arms` through schema `s`: its own
/// training box for the arm it was learnt on, mirrored (y → −y) for the other.
pub fn arm_boxes_mm(s: &Schema, arms: &TwoArms) -> (Option<Box6>, Option<Box6>) {
    let b = training_box_mm(s);
    let own_right = s
        .meta
        .joints
        .iter()
        .any(|j| arms.side_of(j) == Some(Side::Right));
    let mirror = b.map(|b| [b[0], b[1], -b[3], -b[2], b[4], b[5]]);
    if own_right { (b, mirror) } else { (mirror, b) }
}

/// The workspace box (mm: xmin, xmax, ymin, ymax, zmin, zmax) a schema's training data was
/// babbled in, if its data were kept to one: outside it the schema extrapolates.
pub fn training_box_mm(schema: &Schema) -> Option<[f64; 6]> {
    let b = schema.meta.training.workspace_box_m()?;
    let (lo, hi) = (b.min.map(|x| x * 1e3), b.max.map(|x| x * 1e3));
    Some([lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]])
}
