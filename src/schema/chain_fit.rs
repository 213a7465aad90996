//! Learning a kinematic-chain schema from babbling (positions only): Levenberg–Marquardt on its
//! few numbers, from several seeded initialisations, keeping the best training error.
//!
//! Positions-only fitting has basins (SPEC §9: half the random starts stall on a UR5). Random
//! starts are screened in parallel rounds, each learning on its own random subset of the data and
//! judged on one common subset, until one fits it to within `exact_mm`, or at least `min_starts`
//! have run and two agree on the best error, or the starts run out; the best screened starts are
//! then polished on all the data. A start from
//! the robot's description, when one is given, is polished directly.

use std::time::Instant;

use nalgebra::{DMatrix, DVector, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::chain::{ChainSchema, EffectorUnit, JointUnit, UnitKind};
use super::prior::{DescriptionPrior, best_rigid, moved};
use crate::error::{Error, Result};

/// Samples per block of the normal equations.
const BLOCK: usize = 128;

/// Settings of a chain-schema fit. The defaults need no tuning for any serial robot.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ChainFitParams {
    /// Random initialisations at most.
    pub starts: usize,
    /// Random initialisations at least before two agreeing ones end the search (two starts can
    /// stall in the same local minimum).
    pub min_starts: usize,
    /// Samples a random start is screened on.
    pub screen_samples: usize,
    /// Levenberg–Marquardt iterations of a screened start at most.
    pub screen_iterations: usize,
    /// Screened starts polished on all the data.
    pub polished: usize,
    /// Levenberg–Marquardt iterations of a polish at most.
    pub max_iterations: usize,
    /// A start whose training RMSE is at most this (mm) is the fit: no more starts are tried.
    pub exact_mm: f64,
    /// Two starts agree when their training errors are within this factor of each other.
    pub agreement: f64,
    /// Seed of the random initialisations.
    pub seed: u64,
    /// Stop starting new initialisations after this many seconds.
    pub time_limit_s: Option<f64>,
    /// A robust loss (iteratively reweighted): wrong detections do not pull the schema, and
    /// the errors reported are those of the inliers (within 5 robust σ).
    #[serde(default)]
    pub robust: bool,
}

impl Default for ChainFitParams {
    fn default() -> Self {
        ChainFitParams {
            starts: 48,
            min_starts: 16,
            screen_samples: 300,
            screen_iterations: 400,
            polished: 2,
            max_iterations: 400,
            exact_mm: 1e-3,
            agreement: 1.01,
            seed: 1,
            time_limit_s: None,
            robust: true,
        }
    }
}

impl ChainFitParams {
    /// Check the settings: every count at least 1, `exact_mm` finite and ≥ 0, `agreement` ≥ 1, a
    /// time limit positive.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("starts", self.starts),
            ("screen_samples", self.screen_samples),
            ("screen_iterations", self.screen_iterations),
            ("polished", self.polished),
            ("max_iterations", self.max_iterations),
        ] {
            if v == 0 {
                return Err(Error::Invalid(format!(
                    "chain fit {name} = 0: give at least 1"
                )));
            }
        }
        if !(self.exact_mm.is_finite() && self.exact_mm >= 0.0) {
            return Err(Error::Invalid(format!(
                "chain fit exact_mm = {} is not a finite number ≥ 0",
                self.exact_mm
            )));
        }
        if !(self.agreement.is_finite() && self.agreement >= 1.0) {
            return Err(Error::Invalid(format!(
                "chain fit agreement = {} is not a finite factor ≥ 1",
                self.agreement
            )));
        }
        if let Some(t) = self.time_limit_s
            && !(t.is_finite() && t > 0.0)
        {
            return Err(Error::Invalid(format!(
                "chain fit time_limit_s = {t} is not a positive number"
            )));
        }
        Ok(())
    }
}

/// Where a start began.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum StartFrom {
    /// The robot's description.
    Description,
    /// A random initialisation with this seed.
    Random(u64),
    /// A schema given to refine.
    Given,
}

/// How one start ended.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct StartReport {
    /// Where the start began: the description or a seeded random initialisation.
    pub from: StartFrom,
    /// Training RMSE of a screened start on the common screening subset (none for the
    /// description's start).
    pub screen_rmse_mm: Option<f64>,
    /// Training RMSE on all the data, for a polished start.
    pub train_rmse_mm: Option<f64>,
    /// Iterations, screening and polish together.
    pub iterations: usize,
}

/// The result of a fit: the best schema, its training error and every start tried.
#[derive(Debug, Clone)]
pub struct ChainFit {
    /// The learnt chain schema of the best start.
    pub schema: ChainSchema,
    /// RMSE per point of the training samples, inliers only when the loss is robust.
    pub train_rmse_mm: f64,
    /// Training samples beyond 5 robust σ of the fit (outliers; 0 when not robust).
    pub rejected: usize,
    /// Every start tried, in the order they were run.
    pub starts: Vec<StartReport>,
    /// Wall time of the whole fit (s).
    pub elapsed_s: f64,
}

/// `L⁻¹` of the covariance `c` (9 values, row-major; `LLᵀ = c`), or an error naming it as
/// sighting `k`'s when it is not symmetric positive definite.
pub(crate) fn inverse_cholesky(c: &[f64], k: usize) -> Result<nalgebra::Matrix3<f64>> {
    let a = nalgebra::Matrix3::from_row_slice(c);
    let scale = a.abs().max();
    let asymmetric = (a - a.transpose()).abs().max() > 1e-9 * scale;
    (!asymmetric && a.iter().all(|v| v.is_finite()))
        .then(|| a.cholesky())
        .flatten()
        .and_then(|ch| ch.l().try_inverse())
        .filter(|inv| inv.iter().all(|v| v.is_finite()))
        .ok_or_else(|| {
            Error::Invalid(format!(
                "sighting covariance {k} is not a symmetric positive definite 3 × 3 matrix ({c:?})"
            ))
        })
}

/// Whether every 3 × 3 covariance in `noise` (9 values each) is symmetric positive definite;
/// else an error naming the first that is not.
pub(crate) fn check_covariances(noise: &[f64]) -> Result<()> {
    noise
        .chunks_exact(9)
        .enumerate()
        .try_for_each(|(k, c)| inverse_cholesky(c, k).map(|_| ()))
}

/// Joint postures and seen positions to learn from, row-major (rad or m; m), and how much each
/// sighting is to be trusted.
#[derive(Debug, Clone, Copy)]
pub struct Observations<'a> {
    /// Joint values, `samples × joints` (rad, or m for prismatic joints).
    pub q: &'a [f64],
    /// Seen positions, `samples × 3·points` (m).
    pub x: &'a [f64],
    /// Per sample and point, a 3 × 3 factor `R` (row-major, 9 values) whose `RᵀR` weighs that
    /// sighting's residual against the others', as [`sighting_weights`] makes it from the
    /// sightings' covariances. `None`: every sighting and axis alike.
    pub weights: Option<&'a [f64]>,
}

impl<'a> Observations<'a> {
    /// Postures and seen positions, every sighting weighed alike.
    pub fn new(q: &'a [f64], x: &'a [f64]) -> Observations<'a> {
        Observations {
            q,
            x,
            weights: None,
        }
    }

    /// Whole samples of `n` joints and `m` coordinates, as many of each, and a factor per point
    /// when weighed; else an error that `what` begins.
    fn check_whole(&self, what: &str, n: usize, m: usize) -> Result<()> {
        let (q, x) = (self.q.len(), self.x.len());
        if !q.is_multiple_of(n) || !x.is_multiple_of(m) || q / n != x / m {
            return Err(Error::Invalid(format!(
                "{what}: {q} joint values and {x} positions are not whole samples of {n} joints and {m} coordinates"
            )));
        }
        if let Some(w) = self.weights
            && w.len() != 3 * x
        {
            return Err(Error::Invalid(format!(
                "{what}: {} weight values for {} sightings; each takes 9",
                w.len(),
                x / 3
            )));
        }
        Ok(())
    }

    /// Sample `i`'s residual, `predicted` less what was seen, weighed (into `out`, m).
    fn residual(&self, i: usize, predicted: &[f64], out: &mut [f64]) {
        let m = predicted.len();
        let seen = &self.x[i * m..(i + 1) * m];
        match self.weights {
            None => {
                for ((o, p), t) in out.iter_mut().zip(predicted).zip(seen) {
                    *o = p - t;
                }
            }
            Some(w) => {
                for k in 0..m / 3 {
                    let f = &w[(i * m + 3 * k) * 3..][..9];
                    let e = [0, 1, 2].map(|a| predicted[3 * k + a] - seen[3 * k + a]);
                    for a in 0..3 {
                        out[3 * k + a] =
                            f[3 * a] * e[0] + f[3 * a + 1] * e[1] + f[3 * a + 2] * e[2];
                    }
                }
            }
        }
    }
}

/// The weights of sightings from their covariances: `noise` holds a 3 × 3 covariance per
/// sighting (m², row-major, symmetric and positive definite), as a depth camera's detector
/// states it. Each becomes the factor `R = √c̄ L⁻¹` (`LLᵀ` its covariance's Cholesky factor,
/// `c̄` the sightings' mean variance per axis), so that `RᵀR = c̄ Σ⁻¹`: a sighting of the mean
/// variance along every axis weighs as an unweighed one, and a fit's residuals stay in metres.
/// Only the covariances' proportions matter; their scale is what the fit's residuals show.
pub fn sighting_weights(noise: &[f64]) -> Result<Vec<f64>> {
    if noise.is_empty() || !noise.len().is_multiple_of(9) {
        return Err(Error::Invalid(format!(
            "sighting covariances: {} values are not whole 3 × 3 matrices",
            noise.len()
        )));
    }
    let mut factors = Vec::with_capacity(noise.len());
    let mut mean = 0.0;
    for (k, c) in noise.chunks_exact(9).enumerate() {
        let l = inverse_cholesky(c, k)?;
        mean += (c[0] + c[4] + c[8]) / 3.0;
        factors.extend(l.transpose().iter().copied());
    }
    let root = (mean / (noise.len() / 9) as f64).sqrt();
    for f in &mut factors {
        *f *= root;
    }
    Ok(factors)
}

/// What the chain schema is told about the body: the kind of each joint in chain order, and how
/// many leading joints carry each effector point.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChainShape {
    /// The kind of each joint, in chain order.
    pub kinds: Vec<UnitKind>,
    /// For each effector point, how many leading joints carry it.
    pub moved_by: Vec<usize>,
}

impl ChainShape {
    /// The shape of an existing chain schema.
    pub fn of(schema: &ChainSchema) -> ChainShape {
        ChainShape {
            kinds: schema.joints.iter().map(|j| j.kind).collect(),
            moved_by: schema.effectors.iter().map(|e| e.moved_by).collect(),
        }
    }
}

/// Fit a chain schema of `shape` to the observations. `warm` is a start from the robot's
/// description (tried first); `progress` is told each finished start and may stop the fit by
/// returning false.
pub fn fit_chain(
    shape: &ChainShape,
    obs: Observations,
    warm: Option<&ChainSchema>,
    params: &ChainFitParams,
    progress: &mut dyn FnMut(&StartReport, usize) -> bool,
) -> Result<ChainFit> {
    params.validate()?;
    let samples = check_fit_data(shape, obs, warm)?;
    let (n, m) = (shape.kinds.len(), 3 * shape.moved_by.len());
    let t0 = Instant::now();
    let size = params.screen_samples.min(samples);
    // Starts are judged on one evenly spaced subset (recorded data may run in time order).
    let common: Vec<usize> = (0..size).map(|k| k * samples / size).collect();
    let common = gather(obs, &common, n, m);
    let fit = Fit {
        shape,
        obs,
        judge: common.observations(),
        params,
        n,
        m,
        samples,
        size,
        scale: spread(obs.x),
        t0,
    };
    let mut reports: Vec<StartReport> = Vec::new();
    let mut polished: Vec<(ChainSchema, f64)> = Vec::new();
    let mut go_on = true;
    if let Some(w) = warm {
        let (s, rmse, iterations, _) =
            levenberg_marquardt(w.clone(), obs, params.max_iterations, params.robust, None);
        let r = StartReport {
            from: StartFrom::Description,
            screen_rmse_mm: None,
            train_rmse_mm: Some(rmse * 1e3),
            iterations,
        };
        go_on &= progress(&r, 1);
        reports.push(r);
        polished.push((s, rmse * 1e3));
    }
    let warm_exact = polished.iter().any(|p| p.1 <= params.exact_mm);
    let screened = if go_on && !warm_exact {
        fit.screen(&mut reports, progress)
    } else {
        Vec::new()
    };
    fit.polish(screened, &mut reports, &mut polished);
    let (schema, best) = polished
        .into_iter()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .ok_or_else(|| Error::Invalid("chain fit: no start ran".into()))?;
    if !best.is_finite() {
        return Err(Error::Invalid(
            "chain fit: no start reached a finite error (degenerate data?)".into(),
        ));
    }
    schema.validate()?;
    let (_, rejected) = inlier_rmse(&residual_norms(&schema, obs), m / 3, params.robust);
    Ok(ChainFit {
        schema,
        train_rmse_mm: best,
        rejected,
        starts: reports,
        elapsed_s: t0.elapsed().as_secs_f64(),
    })
}

/// Levenberg–Marquardt from `schema` alone, with no random start: the fit of a schema already
/// near its data (after a few more looks). Its starts hold the one refinement.
pub fn refine_chain(
    schema: &ChainSchema,
    obs: Observations,
    params: &ChainFitParams,
) -> Result<ChainFit> {
    refine_chain_with(schema, obs, params, None)
}

/// [`refine_chain`], MAP under `prior` when one is given.
pub fn refine_chain_with(
    schema: &ChainSchema,
    obs: Observations,
    params: &ChainFitParams,
    prior: Option<&DescriptionPrior>,
) -> Result<ChainFit> {
    params.validate()?;
    let shape = ChainShape::of(schema);
    check_fit_data(&shape, obs, Some(schema))?;
    if let Some(p) = prior {
        p.check_shape(schema)?;
    }
    let t0 = Instant::now();
    let (s, rmse, iterations, _) = levenberg_marquardt(
        schema.clone(),
        obs,
        params.max_iterations,
        params.robust,
        prior,
    );
    finished(s, rmse, iterations, StartFrom::Given, obs, params, t0)
}

/// A fit's result from its one kept start.
fn finished(
    s: ChainSchema,
    rmse: f64,
    iterations: usize,
    from: StartFrom,
    obs: Observations,
    params: &ChainFitParams,
    t0: Instant,
) -> Result<ChainFit> {
    if !rmse.is_finite() {
        return Err(Error::Invalid(
            "chain refinement: the error is not finite (degenerate data?)".into(),
        ));
    }
    s.validate()?;
    let (_, rejected) = inlier_rmse(&residual_norms(&s, obs), s.effectors.len(), params.robust);
    Ok(ChainFit {
        schema: s,
        train_rmse_mm: rmse * 1e3,
        rejected,
        starts: vec![StartReport {
            from,
            screen_rmse_mm: None,
            train_rmse_mm: Some(rmse * 1e3),
            iterations,
        }],
        elapsed_s: t0.elapsed().as_secs_f64(),
    })
}

/// The MAP fit of a chain schema under the description's `prior`: from `warm` when given and
/// from the description moved rigidly onto the looks (Kabsch), the lower objective kept. No
/// random start: the prior says the body is near its description, up to the camera's pose.
pub fn fit_chain_map(
    obs: Observations,
    warm: Option<&ChainSchema>,
    params: &ChainFitParams,
    prior: &DescriptionPrior,
) -> Result<ChainFit> {
    params.validate()?;
    let d = prior.description();
    let shape = ChainShape::of(d);
    check_fit_data(&shape, obs, warm)?;
    let t0 = Instant::now();
    let predicted: Vec<f64> = {
        let (n, m) = (d.dof(), d.n_outputs());
        let mut ws = d.workspace();
        let mut out = vec![0.0; obs.q.len() / n * m];
        for (q, x) in obs.q.chunks_exact(n).zip(out.chunks_exact_mut(m)) {
            d.forward(&mut ws, q, x);
        }
        out
    };
    let (r, t) = best_rigid(&predicted, obs.x);
    let mut starts = vec![(moved(d, &r, &t), StartFrom::Description)];
    if let Some(w) = warm {
        starts.push((w.clone(), StartFrom::Given));
    }
    let ends: Vec<_> = starts
        .into_par_iter()
        .map(|(s, from)| {
            let end =
                levenberg_marquardt(s, obs, params.max_iterations, params.robust, Some(prior));
            (end, from)
        })
        .collect();
    let ((s, rmse, iterations, _), from) = ends
        .into_iter()
        .filter(|((_, rmse, _, _), _)| rmse.is_finite())
        .min_by(|a, b| a.0.3.total_cmp(&b.0.3))
        .ok_or_else(|| Error::Invalid("chain fit: no start reached a finite error".into()))?;
    finished(s, rmse, iterations, from, obs, params, t0)
}

/// Whether the observations are whole, finite samples of the shape, enough for the numbers to
/// learn, and the warm start has the shape; the number of samples.
fn check_fit_data(
    shape: &ChainShape,
    obs: Observations,
    warm: Option<&ChainSchema>,
) -> Result<usize> {
    let n = shape.kinds.len();
    let m = 3 * shape.moved_by.len();
    if n == 0 || m == 0 {
        return Err(Error::Invalid(
            "chain fit needs at least one joint and one point".into(),
        ));
    }
    if let Some(&k) = shape.moved_by.iter().find(|&&k| k > n) {
        return Err(Error::Invalid(format!(
            "chain fit: a point moved by {k} joints on a {n}-joint chain"
        )));
    }
    obs.check_whole("chain fit", n, m)?;
    let samples = obs.q.len() / n;
    if samples == 0 {
        return Err(Error::Invalid("chain fit: no samples".into()));
    }
    // Fewer coordinates than numbers to learn fit anything exactly and mean nothing.
    let numbers: usize = shape.kinds.iter().map(|k| k.n_params()).sum::<usize>() + m;
    if samples * m < numbers {
        return Err(Error::Invalid(format!(
            "chain fit: {samples} sample(s) give {} coordinates for {numbers} numbers to learn; \
             give at least {}",
            samples * m,
            numbers.div_ceil(m)
        )));
    }
    let weights = obs.weights.unwrap_or_default();
    if let Some(v) = obs
        .q
        .iter()
        .chain(obs.x)
        .chain(weights)
        .find(|v| !v.is_finite())
    {
        return Err(Error::Invalid(format!(
            "chain fit: the data hold a value that is not finite ({v})"
        )));
    }
    if let Some(w) = warm
        && ChainShape::of(w) != *shape
    {
        return Err(Error::Invalid(
            "chain fit: the warm start's joints or points are not the data's".into(),
        ));
    }
    Ok(samples)
}

/// A random start after screening: the schema, its judged error (mm), its iterations and seed.
type Screened = (ChainSchema, f64, usize, u64);

/// One call of [`fit_chain`]: the data, the subset starts are judged on, the sizes.
struct Fit<'a> {
    shape: &'a ChainShape,
    obs: Observations<'a>,
    judge: Observations<'a>,
    params: &'a ChainFitParams,
    /// Joints and coordinates per sample.
    n: usize,
    m: usize,
    samples: usize,
    /// Samples each start is screened on.
    size: usize,
    /// Spread of the seen points (m), the size random starts are drawn at.
    scale: f64,
    t0: Instant,
}

impl Fit<'_> {
    /// Random starts screened a round of one per thread at a time, until one is exact, enough
    /// agree, time runs out or `progress` says stop.
    fn screen(
        &self,
        reports: &mut Vec<StartReport>,
        progress: &mut dyn FnMut(&StartReport, usize) -> bool,
    ) -> Vec<Screened> {
        let params = self.params;
        let threads = rayon::current_num_threads().max(1);
        let mut screened: Vec<Screened> = Vec::new();
        let mut go_on = true;
        while go_on && screened.len() < params.starts {
            let round: Vec<u64> = (screened.len()..params.starts.min(screened.len() + threads))
                .map(|k| params.seed.wrapping_mul(1_000_003).wrapping_add(k as u64))
                .collect();
            let results: Vec<Screened> = round
                .into_par_iter()
                .map(|seed| self.screen_start(seed))
                .collect();
            for r in results {
                let report = StartReport {
                    from: StartFrom::Random(r.3),
                    screen_rmse_mm: Some(r.1),
                    train_rmse_mm: None,
                    iterations: r.2,
                };
                go_on &= progress(&report, reports.len() + 1);
                reports.push(report);
                screened.push(r);
            }
            let best = screened.iter().map(|s| s.1).fold(f64::INFINITY, f64::min);
            let agreeing = screened
                .iter()
                .filter(|s| s.1 <= best * params.agreement + 1e-9)
                .count();
            let out_of_time = params
                .time_limit_s
                .is_some_and(|t| self.t0.elapsed().as_secs_f64() > t);
            if best <= params.exact_mm
                || (screened.len() >= params.min_starts && agreeing >= 2)
                || out_of_time
            {
                break;
            }
        }
        screened
    }

    /// One random start, fitted briefly on its own random subset and judged on the common one.
    fn screen_start(&self, seed: u64) -> Screened {
        // Each start learns on its own random subset: the basins of one subset of a data set
        // can hide the global fit from every start.
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
        let picks = rand::seq::index::sample(&mut rng, self.samples, self.size).into_vec();
        let picked = gather(self.obs, &picks, self.n, self.m);
        let init = random_init(self.shape, self.scale, seed);
        let (s, _, it, _) = levenberg_marquardt(
            init,
            picked.observations(),
            self.params.screen_iterations,
            self.params.robust,
            None,
        );
        let (judged, _) = inlier_rmse(
            &residual_norms(&s, self.judge),
            self.m / 3,
            self.params.robust,
        );
        (s, judged * 1e3, it, seed)
    }

    /// Polishes the best screened starts and those near it on all the data: a local minimum is
    /// rarely within 1.5x of the best.
    fn polish(
        &self,
        mut screened: Vec<Screened>,
        reports: &mut [StartReport],
        polished: &mut Vec<(ChainSchema, f64)>,
    ) {
        let params = self.params;
        screened.sort_by(|a, b| a.1.total_cmp(&b.1));
        let cut = screened
            .first()
            .map_or(0.0, |s| 1.5 * s.1 + params.exact_mm);
        screened.retain(|s| s.1 <= cut);
        screened.truncate(params.polished);
        let polish: Vec<Screened> = screened
            .into_par_iter()
            .map(|(s, _, it, seed)| {
                let (s, rmse, more, _) =
                    levenberg_marquardt(s, self.obs, params.max_iterations, params.robust, None);
                (s, rmse * 1e3, it + more, seed)
            })
            .collect();
        for (s, rmse, it, seed) in polish {
            if let Some(r) = reports
                .iter_mut()
                .find(|r| r.from == StartFrom::Random(seed))
            {
                r.train_rmse_mm = Some(rmse);
                r.iterations = it;
            }
            polished.push((s, rmse));
        }
    }
}

/// The samples `picks` of the observations, row-major: postures, positions and weights.
fn gather(obs: Observations, picks: &[usize], n: usize, m: usize) -> Gathered {
    let rows = |v: &[f64], k: usize| -> Vec<f64> {
        picks
            .iter()
            .flat_map(|&i| v[i * k..(i + 1) * k].iter().copied())
            .collect()
    };
    Gathered {
        q: rows(obs.q, n),
        x: rows(obs.x, m),
        weights: obs.weights.map(|w| rows(w, 3 * m)),
    }
}

/// Samples gathered from observations, owned.
struct Gathered {
    q: Vec<f64>,
    x: Vec<f64>,
    weights: Option<Vec<f64>>,
}

impl Gathered {
    fn observations(&self) -> Observations<'_> {
        Observations {
            q: &self.q,
            x: &self.x,
            weights: self.weights.as_deref(),
        }
    }
}

/// Root-mean-square distance of the seen points from the base origin (m), at least 1 cm.
fn spread(x: &[f64]) -> f64 {
    let n = (x.len() / 3).max(1) as f64;
    (x.iter().map(|v| v * v).sum::<f64>() / n).sqrt().max(0.01)
}

/// Axes uniform on the sphere; points and effector points N(0, (scale/2)²) about the base.
fn random_init(shape: &ChainShape, scale: f64, seed: u64) -> ChainSchema {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut gauss = |s: f64| {
        Vector3::new(
            rng.sample::<f64, _>(StandardNormal) * s,
            rng.sample::<f64, _>(StandardNormal) * s,
            rng.sample::<f64, _>(StandardNormal) * s,
        )
    };
    let joints = shape
        .kinds
        .iter()
        .map(|&kind| {
            let mut a = gauss(1.0);
            while a.norm() < 1e-6 {
                a = gauss(1.0);
            }
            let point = gauss(0.5 * scale);
            JointUnit {
                kind,
                axis: a.normalize(),
                point: if kind == UnitKind::Revolute {
                    point
                } else {
                    Vector3::zeros()
                },
            }
        })
        .collect();
    let effectors = shape
        .moved_by
        .iter()
        .map(|&moved_by| EffectorUnit {
            point: gauss(0.5 * scale),
            moved_by,
        })
        .collect();
    ChainSchema { joints, effectors }
}

/// Each sample's weighed residual norm (m, over all its points).
fn residual_norms(s: &ChainSchema, obs: Observations) -> Vec<f64> {
    let n = s.dof();
    let m = s.n_outputs();
    let mut ws = s.workspace();
    let mut x = vec![0.0; m];
    let mut e = vec![0.0; m];
    obs.q
        .chunks_exact(n)
        .enumerate()
        .map(|(i, q)| {
            s.forward(&mut ws, q, &mut x);
            obs.residual(i, &x, &mut e);
            e.iter().map(|v| v * v).sum::<f64>().sqrt()
        })
        .collect()
}

/// A robust scale of the residual norms: the median over that of a 3-D unit Gaussian's norm,
/// per point (σ of the noise per axis, for Gaussian residuals).
fn robust_sigma(norms: &[f64], points: usize) -> f64 {
    let mut v = norms.to_vec();
    v.sort_by(f64::total_cmp);
    let median = v.get(v.len() / 2).copied().unwrap_or(0.0);
    median / (1.538 * (points as f64).sqrt())
}

/// Residuals beyond this many robust σ (per point) are outliers.
const INLIER_SIGMAS: f64 = 5.0;

/// Iteratively reweighted least squares: weight 1 within 3σ̂, falling as (δ/r)² beyond, so a
/// wrong detection metres off pulls with nearly nothing. `None`: plain least squares.
fn robust_weights(norms: &[f64], points: usize, robust: bool) -> Option<Vec<f64>> {
    if !robust {
        return None;
    }
    let delta = (3.0 * robust_sigma(norms, points) * (points as f64).sqrt()).max(1e-12);
    Some(
        norms
            .iter()
            .map(|&r| if r <= delta { 1.0 } else { (delta / r).powi(2) })
            .collect(),
    )
}

/// The RMSE per point (m) of the samples within [`INLIER_SIGMAS`] (all of them when not robust),
/// and how many lie beyond.
pub(crate) fn inlier_rmse(norms: &[f64], points: usize, robust: bool) -> (f64, usize) {
    let cut = if robust {
        (INLIER_SIGMAS * robust_sigma(norms, points) * (points as f64).sqrt()).max(1e-9)
    } else {
        f64::INFINITY
    };
    let inliers: Vec<f64> = norms.iter().copied().filter(|r| *r <= cut).collect();
    let rmse = (inliers.iter().map(|r| r * r).sum::<f64>()
        / (inliers.len().max(1) * points) as f64)
        .sqrt();
    (rmse, norms.len() - inliers.len())
}

/// The noise per axis (m) a schema fitted to observations leaves in them: the RMS of its
/// residuals within 5 robust σ (a wild detection left out), per coordinate, grown by
/// √(N / (N − p)) for the `p` numbers the fit took from the `N` coordinates. What an online
/// follower should expect of the same sensor, measured from the sightings alone.
pub fn residual_noise(s: &ChainSchema, q: &[f64], x: &[f64]) -> Result<f64> {
    residual_noise_of(s, Observations::new(q, x), s.n_params())
}

/// [`residual_noise`] of weighed observations (at a sighting of their mean variance) for a fit
/// that took `numbers` independent numbers from the coordinates.
pub fn residual_noise_of(s: &ChainSchema, obs: Observations, numbers: usize) -> Result<f64> {
    residual_noise_dof(s, obs, numbers as f64)
}

/// [`residual_noise_of`] for a fit whose looks took `p` effective numbers (a MAP fit's looks
/// take fewer than its numbers: the trace of its hat matrix).
pub fn residual_noise_dof(s: &ChainSchema, obs: Observations, p: f64) -> Result<f64> {
    let (n, m) = (s.dof(), s.n_outputs());
    obs.check_whole("residual noise", n, m)?;
    let norms = residual_norms(s, obs);
    let points = s.effectors.len();
    let (rmse, outliers) = inlier_rmse(&norms, points, true);
    let coordinates = ((norms.len() - outliers) * m) as f64;
    if coordinates <= p + 0.5 {
        return Err(Error::Invalid(format!(
            "residual noise: {coordinates} coordinates for {p:.1} fitted numbers; give more observations"
        )));
    }
    Ok(rmse / 3f64.sqrt() * (coordinates / (coordinates - p)).sqrt())
}

/// Which samples a schema explains to within 5 robust σ (the rest are outliers).
pub fn inliers(s: &ChainSchema, q: &[f64], x: &[f64]) -> Vec<bool> {
    let norms = residual_norms(s, Observations::new(q, x));
    let points = s.effectors.len();
    let cut = (INLIER_SIGMAS * robust_sigma(&norms, points) * (points as f64).sqrt()).max(1e-9);
    norms.iter().map(|r| *r <= cut).collect()
}

/// The Gauss–Newton information JᵀWJ of a schema over observations (their sightings' weights
/// and robust weights): the inverse of a fit's covariance up to the noise variance.
pub fn information(s: &ChainSchema, obs: Observations) -> Result<DMatrix<f64>> {
    let (n, m) = (s.dof(), s.n_outputs());
    obs.check_whole("information", n, m)?;
    let w = robust_weights(&residual_norms(s, obs), s.effectors.len(), true);
    Ok(normal_equations(s, obs, w.as_deref()).0)
}

/// Half the weighted sum of squared residuals over the observations (m²).
fn half_squared_error(s: &ChainSchema, obs: Observations, weights: Option<&[f64]>) -> f64 {
    residual_norms(s, obs)
        .iter()
        .enumerate()
        .map(|(i, r)| 0.5 * r * r * weights.map_or(1.0, |w| w[i]))
        .sum()
}

/// Gauss–Newton normal equations, weighted per sample: JᵀWJ and JᵀWr, with the half weighted
/// squared error.
fn normal_equations(
    s: &ChainSchema,
    obs: Observations,
    weights: Option<&[f64]>,
) -> (DMatrix<f64>, DVector<f64>, f64) {
    let n = s.dof();
    let m = s.n_outputs();
    let np = s.n_params();
    let mut ws = s.workspace();
    let mut hess = DMatrix::zeros(np, np);
    let mut grad = DVector::zeros(np);
    let mut jac = DMatrix::zeros(BLOCK * m, np);
    let mut res = DVector::zeros(BLOCK * m);
    let mut rows = vec![0.0; m * np];
    let mut x = vec![0.0; m];
    let mut e = vec![0.0; m];
    let mut cost = 0.0;
    let samples = obs.q.len() / n;
    let mut start = 0;
    while start < samples {
        let len = BLOCK.min(samples - start);
        for b in 0..len {
            let i = start + b;
            let sw = weights.map_or(1.0, |w| w[i].sqrt());
            s.param_jacobian(&mut ws, &obs.q[i * n..(i + 1) * n], &mut x, &mut rows);
            obs.residual(i, &x, &mut e);
            for r in 0..m {
                res[b * m + r] = e[r] * sw;
                cost += 0.5 * res[b * m + r].powi(2);
            }
            match obs.weights {
                None => {
                    for r in 0..m {
                        for c in 0..np {
                            jac[(b * m + r, c)] = rows[r * np + c] * sw;
                        }
                    }
                }
                Some(w) => {
                    for k in 0..m / 3 {
                        let f = &w[(i * m + 3 * k) * 3..][..9];
                        for a in 0..3 {
                            let fa = [f[3 * a] * sw, f[3 * a + 1] * sw, f[3 * a + 2] * sw];
                            let r0 = (3 * k) * np;
                            for c in 0..np {
                                jac[(b * m + 3 * k + a, c)] = fa[0] * rows[r0 + c]
                                    + fa[1] * rows[r0 + np + c]
                                    + fa[2] * rows[r0 + 2 * np + c];
                            }
                        }
                    }
                }
            }
        }
        let used = len * m;
        let jb = jac.rows(0, used);
        hess.gemm_tr(1.0, &jb, &jb, 1.0);
        grad.gemv_tr(1.0, &jb, &res.rows(0, used), 1.0);
        start += len;
    }
    (hess, grad, cost)
}

/// The prior a fit is pulled by, with the rigid motion it last found.
struct Pull<'a> {
    prior: &'a DescriptionPrior,
    h: [f64; 6],
}

/// A fit's objective at `s`: the weighted normal equations plus, with a prior, its information,
/// gradient and cost times `sigma2` (the noise variance per axis, so both are in m²).
fn objective(
    s: &ChainSchema,
    obs: Observations,
    weights: Option<&[f64]>,
    pull: &mut Option<Pull>,
    sigma2: f64,
) -> (DMatrix<f64>, DVector<f64>, f64) {
    let (mut hess, mut grad, mut cost) = normal_equations(s, obs, weights);
    if let Some(p) = pull {
        let (hp, gp, cp) = p.prior.normal_equations(s, &mut p.h);
        hess += hp * sigma2;
        grad += gp * sigma2;
        cost += cp * sigma2;
    }
    (hess, grad, cost)
}

/// The noise variance per axis (m²) the residual norms show, robustly: how strongly a prior
/// pulls against the looks.
fn noise_variance(s: &ChainSchema, obs: Observations) -> f64 {
    robust_sigma(&residual_norms(s, obs), s.effectors.len())
        .max(1e-9)
        .powi(2)
}

/// One start of Levenberg–Marquardt (Marquardt's scaling, Nielsen's gain-ratio damping), MAP
/// with a prior. Returns the schema, its training RMSE (m, per point), the iterations run and
/// the objective it ended at (m²).
fn levenberg_marquardt(
    mut s: ChainSchema,
    obs: Observations,
    max_iterations: usize,
    robust: bool,
    prior: Option<&DescriptionPrior>,
) -> (ChainSchema, f64, usize, f64) {
    let points = s.effectors.len();
    let coords = (obs.x.len() / 3).max(1) as f64;
    let rmse = |cost: f64| (2.0 * cost / coords).sqrt();
    let mut pull = prior.map(|prior| Pull { prior, h: [0.0; 6] });
    let mut weights = robust_weights(&residual_norms(&s, obs), points, robust);
    let mut sigma2 = noise_variance(&s, obs);
    let np = s.n_params();
    let mut mu = 1e-3;
    let mut nu = 2.0;
    let mut iterations = 0;
    let (mut hess, mut grad, mut cost) = objective(&s, obs, weights.as_deref(), &mut pull, sigma2);
    let mut stalled = 0;
    while iterations < max_iterations {
        iterations += 1;
        let diag: Vec<f64> = (0..np).map(|i| hess[(i, i)].max(1e-12)).collect();
        let mut a = hess.clone();
        for (i, d) in diag.iter().enumerate() {
            a[(i, i)] += mu * d;
        }
        let Some(llt) = a.cholesky() else {
            mu *= nu;
            nu *= 2.0;
            if mu > 1e12 {
                break;
            }
            continue;
        };
        let step = llt.solve(&(-&grad));
        let current = DVector::from_vec(s.params());
        if step.norm() <= 1e-12 * (current.norm() + 1e-12) {
            break;
        }
        let mut trial = s.clone();
        let p = current + &step;
        trial.set_params(p.as_slice());
        let mut trial_cost = half_squared_error(&trial, obs, weights.as_deref());
        if let Some(pl) = &pull {
            trial_cost += sigma2 * pl.prior.align(&trial.params(), &mut pl.h.clone());
        }
        let predicted: f64 = (0..np)
            .map(|i| 0.5 * step[i] * (mu * diag[i] * step[i] - grad[i]))
            .sum();
        if trial_cost.is_finite() && trial_cost < cost {
            let rho = if predicted > 0.0 {
                (cost - trial_cost) / predicted
            } else {
                1.0
            };
            mu *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
            nu = 2.0;
            let gain = (cost - trial_cost) / cost.max(f64::MIN_POSITIVE);
            s = trial;
            weights = robust_weights(&residual_norms(&s, obs), points, robust);
            sigma2 = noise_variance(&s, obs);
            (hess, grad, cost) = objective(&s, obs, weights.as_deref(), &mut pull, sigma2);
            stalled = if gain < 1e-10 { stalled + 1 } else { 0 };
            // Ten nanometres is noiseless: no body is measured finer.
            if stalled >= 3 || rmse(cost) < 1e-8 {
                break;
            }
        } else {
            mu *= nu;
            nu *= 2.0;
            if mu > 1e12 {
                break;
            }
        }
    }
    let (score, _) = inlier_rmse(&residual_norms(&s, obs), points, robust);
    (s, score, iterations, cost)
}
