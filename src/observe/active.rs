//! Active observation: the next postures to look from are those that most reduce what the schema
//! is unsure of over the workspace that matters.
//!
//! The criterion is the expected reduction of the integrated prediction variance (I-optimal
//! design): over focus postures q_k drawn in the user's ranges (the whole range by default),
//! trace(W P) with W = Σ_k J_kᵀJ_k and P the posterior covariance of the identifiable numbers
//! ([`crate::schema::uncertainty::Posterior`]). A look at posture c with Jacobian J_c removes
//! P J_cᵀ S⁻¹ J_c P, S = σ²I + J_c P J_cᵀ, so its gain is trace(S⁻¹ J_c P W P J_cᵀ). A batch is
//! chosen greedily, the covariance updated after each choice as if its look had been made.
//! Numbers no look has identified get a broad prior, so the first choices identify them.

use nalgebra::{DMatrix, Isometry3, Matrix3, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::kinematics::Limits;
use crate::schema::adapt::ChainAdapter;
use crate::schema::uncertainty::Posterior;

/// Settings of the choice of looks.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LookParams {
    /// Candidate postures drawn for each call, within the limits (and accepted by the caller's
    /// test).
    pub candidates: usize,
    /// Postures the schema should predict well, drawn in the focus ranges.
    pub focus_postures: usize,
    /// Seed of the candidates and the focus postures.
    pub seed: u64,
    /// Prior spread of numbers no look has identified yet (m for points, rad for axes).
    pub unidentified_prior: f64,
    /// The points (indices in the schema's order) whose prediction the looks should improve;
    /// empty: all of them. A marker board's points are seen to learn the effector, which alone
    /// is then the focus.
    pub focus_points: Vec<usize>,
}

impl Default for LookParams {
    fn default() -> Self {
        LookParams {
            candidates: 1000,
            focus_postures: 150,
            seed: 1,
            unidentified_prior: 1.0,
            focus_points: Vec::new(),
        }
    }
}

impl LookParams {
    /// Check the settings: counts at least 1 and at most a million, the prior positive.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("candidates", self.candidates),
            ("focus_postures", self.focus_postures),
        ] {
            if v == 0 || v > 1_000_000 {
                return Err(Error::Invalid(format!(
                    "looks: {name} = {v} is not between 1 and 1,000,000"
                )));
            }
        }
        if !(self.unidentified_prior.is_finite() && self.unidentified_prior > 0.0) {
            return Err(Error::Invalid(format!(
                "looks: unidentified_prior = {} is not a positive number",
                self.unidentified_prior
            )));
        }
        Ok(())
    }
}

/// A chosen look: the posture and what it is expected to take off the focus postures' summed
/// prediction variance (mm²).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChosenLook {
    /// The posture to look from (rad, or m for a prismatic joint), in chain order.
    pub q: Vec<f64>,
    /// Expected reduction of the mean prediction variance over the focus postures (mm², summed
    /// over the points).
    pub gain_mm2: f64,
}

/// Draw a posture uniformly in `ranges`.
pub(crate) fn uniform_in(rng: &mut ChaCha8Rng, ranges: &[Limits]) -> Vec<f64> {
    ranges
        .iter()
        .map(|l| {
            if l.max > l.min {
                rng.random_range(l.min..=l.max)
            } else {
                l.min
            }
        })
        .collect()
}

/// Check `ranges` are `dof` finite intervals within `limits` (when given).
fn check_ranges(what: &str, ranges: &[Limits], dof: usize) -> Result<()> {
    if ranges.len() != dof {
        return Err(Error::Invalid(format!(
            "looks: {} {what} for a {dof}-joint schema",
            ranges.len()
        )));
    }
    for (j, l) in ranges.iter().enumerate() {
        if !(l.min.is_finite() && l.max.is_finite() && l.min <= l.max) {
            return Err(Error::Invalid(format!(
                "looks: {what} of joint {j} [{}, {}] is not a finite interval",
                l.min, l.max
            )));
        }
    }
    Ok(())
}

/// Check each range lies within its joint's limits.
pub(crate) fn check_within(ranges: &[Limits], limits: &[Limits]) -> Result<()> {
    check_ranges("ranges", ranges, limits.len())?;
    if let Some((j, (f, l))) = ranges
        .iter()
        .zip(limits)
        .enumerate()
        .find(|(_, (f, l))| f.min < l.min || f.max > l.max)
    {
        return Err(Error::Invalid(format!(
            "looks: the range of joint {j} [{}, {}] leaves its limits [{}, {}]",
            f.min, f.max, l.min, l.max
        )));
    }
    Ok(())
}

/// How noisy a sighting will be where the camera would see a point: its variance along the
/// camera's line of sight and across it, each a power of the point's depth, fitted to the
/// covariances the camera's detector stated for the looks so far. A depth camera errs more
/// along its rays than across them, and more for far points; a look whose markers would lie
/// far is then worth less.
#[derive(Debug, Clone, PartialEq)]
pub struct SightingNoise {
    camera: Isometry3<f64>,
    /// ln of the variance at 1 m and its power of the depth, along and across the ray.
    along: (f64, f64),
    across: (f64, f64),
    /// The stated sightings' mean variance per axis (m², [`crate::schema::chain_fit::sighting_weights`]'s reference).
    reference: f64,
}

impl SightingNoise {
    /// The model fitted to stated covariances `noise` (9 values a sighting, m²) of sightings at
    /// `points` (m, base frame, 3 a sighting) by a camera at `camera` (looking along its −z);
    /// `None` with fewer than 8 sightings or with one behind the camera.
    pub fn fit(camera: &Isometry3<f64>, points: &[f64], noise: &[f64]) -> Option<SightingNoise> {
        let count = points.len() / 3;
        if count < 8 || noise.len() != 9 * count {
            return None;
        }
        let (mut along, mut across) = (Vec::new(), Vec::new());
        let mut reference = 0.0;
        for (p, c) in points.chunks_exact(3).zip(noise.chunks_exact(9)) {
            let (depth, d) = ray_to(camera, p)?;
            let c = Matrix3::from_row_slice(c);
            let on = d.dot(&(c * d));
            let off = 0.5 * (c.trace() - on);
            if !(on > 0.0 && off > 0.0) {
                return None;
            }
            reference += c.trace() / 3.0;
            along.push((depth.ln(), on.ln()));
            across.push((depth.ln(), off.ln()));
        }
        Some(SightingNoise {
            camera: *camera,
            along: line_fit(&along)?,
            across: line_fit(&across)?,
            reference: reference / count as f64,
        })
    }

    /// The variances (m²) along and across the ray expected of a sighting at depth `depth` (m).
    pub fn variances(&self, depth: f64) -> (f64, f64) {
        let at = |(a, b): (f64, f64)| (a + b * depth.ln()).exp();
        (at(self.along), at(self.across))
    }

    /// Weigh a look's Jacobian rows (3 a point) by the sightings the camera would make of the
    /// points at `x` (m): each point's rows multiplied by `√c̄ C⁻½`, as the fit weighs them.
    fn weigh(&self, x: &[f64], j: &mut DMatrix<f64>) {
        for (k, p) in x.chunks_exact(3).enumerate() {
            let Some((depth, d)) = ray_to(&self.camera, p) else {
                continue;
            };
            let (on, off) = self.variances(depth);
            let (a, b) = ((self.reference / off).sqrt(), (self.reference / on).sqrt());
            // √c̄ C⁻½ = a (I − ddᵀ) + b ddᵀ.
            let r = Matrix3::identity() * a + d * d.transpose() * (b - a);
            let rows = j.rows(3 * k, 3).clone_owned();
            j.rows_mut(3 * k, 3).copy_from(&(r * rows));
        }
    }
}

/// The depth of `p` (m, base frame) in front of `camera` and the unit ray to it; `None` behind.
fn ray_to(camera: &Isometry3<f64>, p: &[f64]) -> Option<(f64, Vector3<f64>)> {
    let p = Point3::new(p[0], p[1], p[2]);
    let depth = -camera.inverse_transform_point(&p).z;
    let v = p - Point3::from(camera.translation.vector);
    (depth > 1e-3 && v.norm() > 1e-3).then(|| (depth, v.normalize()))
}

/// The least-squares line `y = a + b x` through `(x, y)` pairs (`None` when the x do not vary).
fn line_fit(xy: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = xy.len() as f64;
    let (mx, my) = xy
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (sxx, sxy) = xy.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + (x - mx) * (x - mx), b + (x - mx) * (y - my))
    });
    if sxx <= 1e-12 * n {
        return Some((my, 0.0));
    }
    let b = sxy / sxx;
    (b.is_finite()).then_some((my - b * mx, b))
}

/// Choose `count` postures to look from next, within `limits`, for the focus `ranges` (the
/// limits when `None`). `accept` is the caller's test of a candidate (free of self-collision,
/// markers in view); a posture it refuses is never chosen.
pub fn next_looks(
    posterior: &Posterior,
    limits: &[Limits],
    focus: Option<&[Limits]>,
    count: usize,
    params: &LookParams,
    accept: &(dyn Fn(&[f64]) -> bool + Sync),
) -> Result<Vec<ChosenLook>> {
    next_looks_seen_by(posterior, limits, focus, count, params, accept, None)
}

/// [`next_looks`], each candidate's sightings weighed by the noise `sighting` expects of them
/// (the fit weighs the sightings it is given by their stated covariances; a look whose markers
/// would lie far from a depth camera then tells less).
pub fn next_looks_seen_by(
    posterior: &Posterior,
    limits: &[Limits],
    focus: Option<&[Limits]>,
    count: usize,
    params: &LookParams,
    accept: &(dyn Fn(&[f64]) -> bool + Sync),
    sighting: Option<&SightingNoise>,
) -> Result<Vec<ChosenLook>> {
    params.validate()?;
    let schema = posterior.schema();
    let (n, m, r) = (schema.dof(), schema.n_outputs(), posterior.numbers());
    check_ranges("limits", limits, n)?;
    if let Some(f) = focus {
        check_ranges("focus ranges", f, n)?;
        check_within(f, limits)?;
    }
    if count == 0 || count > params.candidates {
        return Err(Error::Invalid(format!(
            "looks: {count} looks asked for from {} candidates; ask for 1 to {}",
            params.candidates, params.candidates
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed ^ 0x100c5);
    if let Some(&k) = params.focus_points.iter().find(|&&k| k >= m / 3) {
        return Err(Error::Invalid(format!(
            "looks: focus point {k} of a schema of {} points",
            m / 3
        )));
    }
    let focus_rows: Vec<usize> = params
        .focus_points
        .iter()
        .flat_map(|&k| 3 * k..3 * k + 3)
        .collect();
    let focus_ranges = focus.unwrap_or(limits);
    // The posture's predicted points and the Jacobian over the identifiable numbers.
    let predicted_at = |q: &[f64]| {
        let mut ws = schema.workspace();
        let mut x = vec![0.0; m];
        let mut rows = vec![0.0; m * schema.n_params()];
        let mut j = DMatrix::zeros(m, r);
        posterior.jacobian(&mut ws, q, &mut x, &mut rows, &mut j);
        (x, j)
    };
    let jacobian_at = |q: &[f64]| predicted_at(q).1;
    let focus_q: Vec<Vec<f64>> = (0..params.focus_postures)
        .map(|_| uniform_in(&mut rng, focus_ranges))
        .collect();
    let weight = focus_q
        .par_iter()
        .map(|q| {
            let j = jacobian_at(q);
            if focus_rows.is_empty() {
                j.transpose() * j
            } else {
                let jf = j.select_rows(&focus_rows);
                jf.transpose() * jf
            }
        })
        .reduce(|| DMatrix::zeros(r, r), |a, b| a + b)
        / params.focus_postures as f64;
    // A candidate's Jacobian as the fit would weigh its sightings.
    let seen_at = |q: &[f64]| {
        let (x, mut j) = predicted_at(q);
        if let Some(s) = sighting {
            s.weigh(&x, &mut j);
        }
        j
    };
    let candidates = draw_candidates(&mut rng, limits, params.candidates, accept)?;
    let jacobians: Vec<DMatrix<f64>> = candidates.par_iter().map(|q| seen_at(q)).collect();
    let mut p = posterior.covariance().clone();
    let prior = params.unidentified_prior.powi(2);
    for u in posterior.unidentified_directions() {
        p += u * u.transpose() * prior;
    }
    let noise2 = posterior.noise_m().powi(2);
    let mut taken = vec![false; candidates.len()];
    let mut chosen = Vec::with_capacity(count);
    for _ in 0..count {
        let gains: Vec<f64> = jacobians
            .par_iter()
            .zip(&taken)
            .map(|(j, &t)| {
                if t {
                    f64::NEG_INFINITY
                } else {
                    gain(j, &p, &weight, noise2)
                }
            })
            .collect();
        let (best, g) = gains
            .iter()
            .copied()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .ok_or_else(|| Error::Invalid("looks: no candidate".into()))?;
        taken[best] = true;
        let (q, j, g) = climb(
            candidates[best].clone(),
            jacobians[best].clone(),
            g,
            limits,
            &|q: &[f64]| accept(q).then(|| seen_at(q)),
            &|j: &DMatrix<f64>| gain(j, &p, &weight, noise2),
        );
        look_made(&mut p, &j, noise2)?;
        chosen.push(ChosenLook {
            q,
            gain_mm2: g * 1e6,
        });
    }
    Ok(chosen)
}

/// `count` postures uniform in `limits` that `accept` takes; an error when it takes almost
/// none.
fn draw_candidates(
    rng: &mut ChaCha8Rng,
    limits: &[Limits],
    count: usize,
    accept: &(dyn Fn(&[f64]) -> bool + Sync),
) -> Result<Vec<Vec<f64>>> {
    let mut candidates = Vec::with_capacity(count);
    let mut draws = 0usize;
    while candidates.len() < count {
        draws += 1;
        if draws > 100 * count {
            return Err(Error::Invalid(format!(
                "looks: only {} of {count} candidate postures were accepted in {} draws; the \
                 constraints leave almost no posture to look from",
                candidates.len(),
                draws - 1
            )));
        }
        let q = uniform_in(rng, limits);
        if accept(&q) {
            candidates.push(q);
        }
    }
    Ok(candidates)
}

/// The covariance `p` after a look with Jacobian `j` and noise variance `noise2` per axis (the
/// Kalman update, as if the look had been made).
fn look_made(p: &mut DMatrix<f64>, j: &DMatrix<f64>, noise2: f64) -> Result<()> {
    let a = j * &*p;
    let s = &a * j.transpose() + DMatrix::identity(j.nrows(), j.nrows()) * noise2;
    let s_inv = s
        .try_inverse()
        .ok_or_else(|| Error::Invalid("looks: a look's innovation is singular".into()))?;
    *p -= a.transpose() * s_inv * &a;
    Ok(())
}

/// Climb from the best candidate one joint at a time, to its limits or a quarter of its range
/// either way, while the gain grows: informative postures often lie where few uniform
/// candidates fall, at a joint's end.
fn climb(
    mut q: Vec<f64>,
    mut j: DMatrix<f64>,
    mut g: f64,
    limits: &[Limits],
    jacobian: &dyn Fn(&[f64]) -> Option<DMatrix<f64>>,
    gain: &dyn Fn(&DMatrix<f64>) -> f64,
) -> (Vec<f64>, DMatrix<f64>, f64) {
    for _ in 0..3 {
        let mut better = false;
        for (k, l) in limits.iter().enumerate() {
            let step = 0.25 * (l.max - l.min);
            for v in [l.min, l.max, q[k] - step, q[k] + step] {
                let v = v.clamp(l.min, l.max);
                if v == q[k] {
                    continue;
                }
                let mut t = q.clone();
                t[k] = v;
                let Some(jt) = jacobian(&t) else { continue };
                let gt = gain(&jt);
                if gt > g * (1.0 + 1e-9) {
                    (q, j, g) = (t, jt, gt);
                    better = true;
                }
            }
        }
        if !better {
            break;
        }
    }
    (q, j, g)
}

/// trace(S⁻¹ J P W P Jᵀ) with S = σ²I + J P Jᵀ: what a look with Jacobian `j` takes off
/// trace(W P).
fn gain(j: &DMatrix<f64>, p: &DMatrix<f64>, w: &DMatrix<f64>, noise2: f64) -> f64 {
    let a = j * p;
    let mut s = &a * j.transpose();
    for i in 0..s.nrows() {
        s[(i, i)] += noise2;
    }
    let Some(s_inv) = s.try_inverse() else {
        return f64::NEG_INFINITY;
    };
    let b = &a * w * a.transpose();
    (s_inv * b).trace()
}

/// The posture to look from next while the online follower watches the body for a change: the
/// one of `params.candidates` drawn within `limits` (and taken by `accept`) where a look tells
/// `adapter` most ([`ChainAdapter::look_values`]): while a change is weighed, where it most
/// reduces the expected error of `params.focus_points` over `params.focus_postures` drawn in the
/// limits; otherwise where a small change would show.
pub fn next_look_following(
    adapter: &ChainAdapter,
    limits: &[Limits],
    params: &LookParams,
    accept: &(dyn Fn(&[f64]) -> bool + Sync),
) -> Result<Vec<f64>> {
    params.validate()?;
    check_ranges("limits", limits, adapter.schema().dof())?;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed ^ 0xf0110);
    let range: Vec<Vec<f64>> = (0..params.focus_postures)
        .map(|_| uniform_in(&mut rng, limits))
        .collect();
    let mut candidates = draw_candidates(&mut rng, limits, params.candidates, accept)?;
    let values = adapter.look_values(&candidates, &range, &params.focus_points)?;
    let best = values
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |b| b.0);
    Ok(candidates.swap_remove(best))
}
