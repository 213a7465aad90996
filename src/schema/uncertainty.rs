//! How sure a kinematic-chain schema is of itself: the posterior of its numbers after a fit, the
//! error it predicts at any posture (1σ and 95 %), and which of its numbers the looks so far
//! cannot tell apart.
//!
//! A rotation unit's axis only moves across itself and its point only across the axis (along
//! them nothing the schema predicts changes), and a translation unit's axis only across itself.
//! The posterior therefore lives on the numbers a seen position can tell apart: 4 per rotation,
//! 2 per translation and 3 per effector point, the 4R + 2P + 3 of position-only calibration
//! (Zhuang, Roth and Hamano, IEEE T-RA 1992). Over those it is the Gauss–Newton posterior of the
//! robust fit, σ̂²(BᵀJᵀWJB)⁺, with σ̂ the noise the fit leaves in its own looks
//! ([`super::chain_fit::residual_noise`]).

use nalgebra::{DMatrix, DVector, Matrix3, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};

use super::chain::{ChainSchema, ChainSchemaWorkspace, UnitKind};
use super::chain_fit::{self, Observations};
use super::prior::DescriptionPrior;
use crate::error::{Error, Result};

/// Where a schema file's training record keeps the posterior.
pub const POSTERIOR_KEY: &str = "posterior";

/// Directions whose scaled information is below this share of the largest are not identified.
const UNIDENTIFIED: f64 = 1e-9;

/// A group of a chain schema's learnt numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "part", content = "index")]
pub enum Part {
    /// The axis of a joint unit (0-based, chain order).
    JointAxis(usize),
    /// Where a rotation unit's axis passes (0-based, chain order).
    JointPoint(usize),
    /// An effector point (0-based).
    Effector(usize),
}

impl std::fmt::Display for Part {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Part::JointAxis(j) => write!(f, "joint {j}'s axis direction"),
            Part::JointPoint(j) => write!(f, "joint {j}'s axis position"),
            Part::Effector(e) => write!(f, "effector point {e}"),
        }
    }
}

/// One direction of the numbers that no look so far can tell apart: the parts it moves, with
/// their share of it (largest first, those over 5 %).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unidentified {
    /// The parts the direction moves and the share of the direction in each (0 to 1).
    pub parts: Vec<(Part, f64)>,
}

impl std::fmt::Display for Unidentified {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<String> = self
            .parts
            .iter()
            .map(|(p, s)| format!("{p} ({:.0} %)", 100.0 * s))
            .collect();
        write!(f, "{}", names.join(" with "))
    }
}

/// What the looks so far identify: the rank of the identification Jacobian over the numbers a
/// position can tell apart, and the directions that are missing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observability {
    /// Numbers a seen position can tell apart (4 per rotation, 2 per translation, 3 per point).
    pub numbers: usize,
    /// Rank of the identification Jacobian over them.
    pub rank: usize,
    /// The largest over the smallest identified scaled information: how much worse the weakest
    /// identified direction is known than the best.
    pub condition: f64,
    /// The directions the looks do not identify.
    pub unidentified: Vec<Unidentified>,
}

impl Observability {
    /// Whether every number a position can tell apart is identified.
    pub fn complete(&self) -> bool {
        self.rank == self.numbers
    }
}

/// The error a schema expects of one predicted point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PointError {
    /// Root mean square of the point's expected 3-D error (mm): √trace of its covariance.
    pub sigma_mm: f64,
    /// The distance within which the true point lies with probability 0.95 (mm).
    pub p95_mm: f64,
    /// Whether the point moves with numbers no look has identified: then the error is larger
    /// than these figures by an unknown amount.
    pub unidentified: bool,
}

/// The posterior of a chain schema's numbers: the schema, its covariance over the numbers a
/// position can tell apart, the noise it was measured with, and what the looks left unidentified.
#[derive(Debug, Clone)]
pub struct Posterior {
    schema: ChainSchema,
    /// `n_params × numbers`: a step in the identifiable numbers as a step in the schema's.
    basis: DMatrix<f64>,
    /// The part each identifiable number belongs to.
    parts: Vec<Part>,
    /// Covariance of the identifiable numbers (m², rad·m, rad²), σ̂² included.
    covariance: DMatrix<f64>,
    /// Unidentified directions in the identifiable numbers, unit length.
    null: Vec<DVector<f64>>,
    observability: Observability,
    /// The information over the schema's numbers it was built from (its record).
    information: DMatrix<f64>,
    noise_m: f64,
    looks: usize,
}

/// What a schema file keeps of a posterior: enough to build it again for the same schema.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PosteriorRecord {
    /// The noise per axis of the looks (m).
    pub noise_m: f64,
    /// The looks it was measured on.
    pub looks: usize,
    /// The information JᵀWJ over the schema's numbers, row-major (`n_params²` values).
    pub information: Vec<f64>,
}

/// Two unit vectors across `w`.
pub(crate) fn across_axis(w: &Vector3<f64>) -> [Vector3<f64>; 2] {
    let pick = if w.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let a = w.cross(&pick).normalize();
    [a, w.cross(&a)]
}

/// The identifiable numbers of a schema: the basis from them to the schema's numbers, and the
/// part of each.
fn identifiable_basis(s: &ChainSchema) -> (DMatrix<f64>, Vec<Part>) {
    let mut columns: Vec<(usize, Vector3<f64>, Part)> = Vec::new();
    let mut at = 0;
    for (j, u) in s.joints.iter().enumerate() {
        let [a, b] = across_axis(&u.axis);
        columns.push((at, a, Part::JointAxis(j)));
        columns.push((at, b, Part::JointAxis(j)));
        at += 3;
        if u.kind == UnitKind::Revolute {
            columns.push((at, a, Part::JointPoint(j)));
            columns.push((at, b, Part::JointPoint(j)));
            at += 3;
        }
    }
    for e in 0..s.effectors.len() {
        for k in 0..3 {
            columns.push((at, Vector3::ith(k, 1.0), Part::Effector(e)));
        }
        at += 3;
    }
    let mut basis = DMatrix::zeros(s.n_params(), columns.len());
    for (c, (row, v, _)) in columns.iter().enumerate() {
        for k in 0..3 {
            basis[(row + k, c)] = v[k];
        }
    }
    (basis, columns.into_iter().map(|c| c.2).collect())
}

impl Posterior {
    /// The posterior of `schema` fitted to the looks `q`, `x` (row-major, rad and m): the robust
    /// information of the looks, and the noise the schema leaves in them.
    pub fn of_fit(schema: &ChainSchema, q: &[f64], x: &[f64]) -> Result<Posterior> {
        Posterior::of_fit_with(schema, Observations::new(q, x), None)
    }

    /// The posterior of `schema` fitted to the looks, their sightings weighed as `obs` says, and
    /// MAP under the description's `prior` when given: the looks' robust information plus the
    /// prior's (times σ̂², in the looks' units), with σ̂ the noise left in the looks for the
    /// numbers they took (with a prior, the trace of the hat matrix).
    pub fn of_fit_with(
        schema: &ChainSchema,
        obs: Observations,
        prior: Option<&DescriptionPrior>,
    ) -> Result<Posterior> {
        let looks = obs.q.len() / schema.dof();
        let info = chain_fit::information(schema, obs)?;
        let (basis, _) = identifiable_basis(schema);
        let mut noise = chain_fit::residual_noise_of(schema, obs, basis.ncols())?;
        let Some(prior) = prior else {
            return Posterior::from_information(schema, &info, noise, looks);
        };
        let pinfo = prior.information(schema)?;
        let looks_r = basis.transpose() * &info * &basis;
        let prior_r = basis.transpose() * &pinfo * &basis;
        for _ in 0..3 {
            let total = &looks_r + &prior_r * (noise * noise);
            let p = match total.clone().pseudo_inverse(1e-12 * total.norm()) {
                Ok(inv) => (inv * &looks_r).trace(),
                Err(_) => basis.ncols() as f64,
            };
            noise = chain_fit::residual_noise_dof(schema, obs, p)?;
        }
        let total = info + pinfo * (noise * noise);
        Posterior::from_information(schema, &total, noise, looks)
    }

    /// The posterior from the information JᵀWJ over the schema's numbers (as
    /// [`chain_fit::information`] gives it) and the noise per axis of the looks (m).
    pub fn from_information(
        schema: &ChainSchema,
        information: &DMatrix<f64>,
        noise_m: f64,
        looks: usize,
    ) -> Result<Posterior> {
        schema.validate()?;
        let np = schema.n_params();
        if information.shape() != (np, np) {
            return Err(Error::Invalid(format!(
                "posterior: the information is {}×{}, the schema has {np} numbers",
                information.nrows(),
                information.ncols()
            )));
        }
        if !(noise_m.is_finite() && noise_m > 0.0) {
            return Err(Error::Invalid(format!(
                "posterior: the noise per axis {noise_m} m is not a positive number"
            )));
        }
        if information.iter().any(|v| !v.is_finite()) {
            return Err(Error::Invalid(
                "posterior: the information holds a value that is not finite".into(),
            ));
        }
        let (basis, parts) = identifiable_basis(schema);
        let reduced = basis.transpose() * information * &basis;
        let r = reduced.nrows();
        // Jacobi scaling: axes (rad) and points (m) are then weighed alike.
        let diag: Vec<f64> = (0..r).map(|i| reduced[(i, i)].max(0.0).sqrt()).collect();
        let largest = diag.iter().copied().fold(0.0, f64::max);
        let scale: Vec<f64> = diag
            .iter()
            .map(|&d| {
                if d > 1e-12 * largest {
                    d
                } else {
                    largest.max(1.0)
                }
            })
            .collect();
        let scaled = DMatrix::from_fn(r, r, |i, j| reduced[(i, j)] / (scale[i] * scale[j]));
        let eig = SymmetricEigen::new(scaled);
        let top = eig.eigenvalues.iter().copied().fold(0.0, f64::max);
        let mut covariance = DMatrix::zeros(r, r);
        let mut null = Vec::new();
        let mut weakest = f64::INFINITY;
        for (k, &l) in eig.eigenvalues.iter().enumerate() {
            let v = eig.eigenvectors.column(k);
            if top > 0.0 && l > UNIDENTIFIED * top {
                weakest = weakest.min(l);
                covariance += v * v.transpose() / l;
            } else {
                null.push(DVector::from_fn(r, |i, _| v[i]));
            }
        }
        for i in 0..r {
            for j in 0..r {
                covariance[(i, j)] *= noise_m * noise_m / (scale[i] * scale[j]);
            }
        }
        let unidentified = null.iter().map(|v| name_direction(v, &parts)).collect();
        // Directions in the identifiable numbers' own units, for the unbounded-point test.
        let null = null
            .into_iter()
            .map(|v| {
                let u = DVector::from_fn(r, |i, _| v[i] / scale[i]);
                let n = u.norm();
                u / n
            })
            .collect::<Vec<_>>();
        let observability = Observability {
            numbers: r,
            rank: r - null.len(),
            condition: if weakest.is_finite() {
                top / weakest
            } else {
                f64::INFINITY
            },
            unidentified,
        };
        Ok(Posterior {
            schema: schema.clone(),
            basis,
            parts,
            covariance,
            null,
            observability,
            information: information.clone(),
            noise_m,
            looks,
        })
    }

    /// What a schema file keeps of the posterior.
    pub fn record(&self) -> PosteriorRecord {
        PosteriorRecord {
            noise_m: self.noise_m,
            looks: self.looks,
            information: self.information.transpose().as_slice().to_vec(),
        }
    }

    /// The posterior of `schema` from its file's record; `file` names it in errors.
    pub fn from_record(schema: &ChainSchema, r: &PosteriorRecord, file: &str) -> Result<Posterior> {
        let np = schema.n_params();
        if r.information.len() != np * np {
            return Err(Error::Invalid(format!(
                "{file}: the posterior's information holds {} values; the schema's {np} numbers \
                 need {}",
                r.information.len(),
                np * np
            )));
        }
        let info = DMatrix::from_row_slice(np, np, &r.information);
        Posterior::from_information(schema, &info, r.noise_m, r.looks)
            .map_err(|e| Error::Invalid(format!("{file}: {e}")))
    }

    /// The schema the posterior is of.
    pub fn schema(&self) -> &ChainSchema {
        &self.schema
    }

    /// What the looks identify.
    pub fn observability(&self) -> &Observability {
        &self.observability
    }

    /// The noise per axis of the looks (m), as the fit left it.
    pub fn noise_m(&self) -> f64 {
        self.noise_m
    }

    /// The looks the posterior was measured on.
    pub fn looks(&self) -> usize {
        self.looks
    }

    /// Numbers a position can tell apart.
    pub fn numbers(&self) -> usize {
        self.parts.len()
    }

    /// Covariance of the identifiable numbers (m², rad·m, rad²).
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.covariance
    }

    /// The directions of the identifiable numbers no look has identified (unit length).
    pub fn unidentified_directions(&self) -> &[DVector<f64>] {
        &self.null
    }

    /// The 1σ spread of each part's numbers (rad for an axis, mm for a point), largest first
    /// within each kind: what the schema knows least.
    pub fn part_sigmas(&self) -> Vec<(Part, f64)> {
        let mut out: Vec<(Part, f64)> = Vec::new();
        for (i, p) in self.parts.iter().enumerate() {
            let v = self.covariance[(i, i)];
            match out.last_mut() {
                Some((q, s)) if q == p => *s += v,
                _ => out.push((*p, v)),
            }
        }
        for (p, s) in &mut out {
            *s = match p {
                Part::JointAxis(_) => s.sqrt(),
                _ => s.sqrt() * 1e3,
            };
        }
        out
    }

    /// The Jacobian of the predicted positions with respect to the identifiable numbers at
    /// `q`: `3·points × numbers`, into `out` (the positions into `x`).
    pub fn jacobian(
        &self,
        ws: &mut ChainSchemaWorkspace,
        q: &[f64],
        x: &mut [f64],
        rows: &mut [f64],
        out: &mut DMatrix<f64>,
    ) {
        let (m, np) = (self.schema.n_outputs(), self.schema.n_params());
        self.schema.param_jacobian(ws, q, x, rows);
        let j = DMatrix::from_row_slice(m, np, rows);
        j.mul_to(&self.basis, out);
    }

    /// The error the schema expects of each of its points at posture `q` (rad or m).
    pub fn predicted_error(&self, q: &[f64]) -> Result<Vec<PointError>> {
        if q.len() != self.schema.dof() {
            return Err(Error::Invalid(format!(
                "predicted error: {} joint values for a {}-joint schema",
                q.len(),
                self.schema.dof()
            )));
        }
        if let Some(v) = q.iter().find(|v| !v.is_finite()) {
            return Err(Error::Invalid(format!(
                "predicted error: a joint value is not finite ({v})"
            )));
        }
        let (m, np, r) = (
            self.schema.n_outputs(),
            self.schema.n_params(),
            self.numbers(),
        );
        let mut ws = self.schema.workspace();
        let mut x = vec![0.0; m];
        let mut rows = vec![0.0; m * np];
        let mut j = DMatrix::zeros(m, r);
        self.jacobian(&mut ws, q, &mut x, &mut rows, &mut j);
        let c = &j * &self.covariance * j.transpose();
        Ok((0..m / 3)
            .map(|k| {
                let ck = c.fixed_view::<3, 3>(3 * k, 3 * k).into_owned();
                let jk = j.rows(3 * k, 3);
                let moves = jk.norm();
                let unidentified = self
                    .null
                    .iter()
                    .any(|u| (jk * u).norm() > 1e-6 * moves.max(1e-12));
                point_error(&ck, unidentified)
            })
            .collect())
    }
}

impl Posterior {
    /// The root mean square error the schema expects over postures `q` (row-major): √ of the
    /// mean over their points of σ² (mm), and whether any point there moves with unidentified
    /// numbers.
    pub fn expected_rmse_mm(&self, q: &[f64]) -> Result<(f64, bool)> {
        let n = self.schema.dof();
        if n == 0 || !q.len().is_multiple_of(n) || q.is_empty() {
            return Err(Error::Invalid(format!(
                "expected error: {} joint values are not whole postures of {n} joints",
                q.len()
            )));
        }
        let (mut sq, mut points, mut unidentified) = (0.0, 0usize, false);
        for p in q.chunks_exact(n) {
            for e in self.predicted_error(p)? {
                sq += e.sigma_mm * e.sigma_mm;
                points += 1;
                unidentified |= e.unidentified;
            }
        }
        Ok(((sq / points as f64).sqrt(), unidentified))
    }
}

/// The 1σ and 95 % figures of a 3-D Gaussian error of covariance `c` (m²).
fn point_error(c: &Matrix3<f64>, unidentified: bool) -> PointError {
    let l = SymmetricEigen::new(*c).eigenvalues.map(|v| v.max(0.0));
    PointError {
        sigma_mm: l.sum().sqrt() * 1e3,
        p95_mm: norm_quantile(&[l[0], l[1], l[2]], 0.95) * 1e3,
        unidentified,
    }
}

/// The `p` quantile of |e| for e Gaussian with these variances along its principal axes:
/// |e|² matched by its first two moments to g·χ²ₕ (Welch–Satterthwaite), χ²ₕ's quantile by
/// Wilson and Hilferty's cube root. Within 1.3 % of the exact radius from one axis to three.
pub fn norm_quantile(variances: &[f64], p: f64) -> f64 {
    let a: f64 = variances.iter().sum();
    let b: f64 = variances.iter().map(|v| v * v).sum();
    if a <= 0.0 || b <= 0.0 {
        return 0.0;
    }
    let g = b / a;
    let h = a * a / b;
    let z = standard_normal_quantile(p);
    let t = 2.0 / (9.0 * h);
    let chi2 = h * (1.0 - t + z * t.sqrt()).max(0.0).powi(3);
    (g * chi2).sqrt()
}

/// The standard normal's `p` quantile (Acklam's rational approximation, relative error below
/// 1.2e-9).
fn standard_normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// The parts an unidentified direction (scaled, unit) moves, over 5 % of it each.
fn name_direction(v: &DVector<f64>, parts: &[Part]) -> Unidentified {
    let mut shares: Vec<(Part, f64)> = Vec::new();
    for (i, p) in parts.iter().enumerate() {
        let s = v[i] * v[i];
        match shares.iter_mut().find(|(q, _)| q == p) {
            Some((_, t)) => *t += s,
            None => shares.push((*p, s)),
        }
    }
    shares.retain(|(_, s)| *s > 0.05);
    shares.sort_by(|a, b| b.1.total_cmp(&a.1));
    Unidentified { parts: shares }
}

/// The information JᵀJ over `schema`'s numbers of one look from posture `q` (rad, or m for a
/// prismatic joint) with every point seen at unit weight: what the look adds to the
/// information a [`Posterior::from_information`] is built from.
pub fn look_information(schema: &ChainSchema, q: &[f64]) -> Result<DMatrix<f64>> {
    look_information_seen(schema, q, None)
}

/// [`look_information`] of a look whose points were seen with the covariances `seen.0` (9
/// values a point, m²), in the units of a posterior whose noise per axis is `seen.1` (m):
/// `Jᵀ (σ² Σ⁻¹) J`.
pub fn look_information_seen(
    schema: &ChainSchema,
    q: &[f64],
    seen: Option<(&[f64], f64)>,
) -> Result<DMatrix<f64>> {
    if q.len() != schema.dof() {
        return Err(Error::Invalid(format!(
            "look information: {} joint values for a {}-joint schema",
            q.len(),
            schema.dof()
        )));
    }
    if let Some(v) = q.iter().find(|v| !v.is_finite()) {
        return Err(Error::Invalid(format!(
            "look information: a joint value is not finite ({v})"
        )));
    }
    let (m, np) = (schema.n_outputs(), schema.n_params());
    let mut ws = schema.workspace();
    let mut x = vec![0.0; m];
    let mut rows = vec![0.0; m * np];
    schema.param_jacobian(&mut ws, q, &mut x, &mut rows);
    let mut j = DMatrix::from_row_slice(m, np, &rows);
    if let Some((noise, sigma)) = seen {
        if noise.len() != 3 * m {
            return Err(Error::Invalid(format!(
                "look information: {} covariance values for {} points; each takes 9",
                noise.len(),
                m / 3
            )));
        }
        for (k, c) in noise.chunks_exact(9).enumerate() {
            let r = chain_fit::inverse_cholesky(c, k)? * sigma;
            let rows = j.rows(3 * k, 3).clone_owned();
            j.rows_mut(3 * k, 3).copy_from(&(r * rows));
        }
    }
    Ok(j.transpose() * j)
}
