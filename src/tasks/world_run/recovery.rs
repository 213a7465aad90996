//! Change recovery in a world: a change struck after learning, followed online look by look,
//! the followed schema judged against the referee's truth after each.

use std::time::Instant;

use crate::error::{Error, Result};
use crate::kinematics::Chain;
use crate::schema::SchemaMap;
use crate::schema::adapt::{AdaptParams, ChainAdapter, ChangedPart};
use crate::schema::chain::ChainSchema;
use crate::schema::eval::ErrorStats;
use crate::world::{Referee, Settle, World, babble};

/// How a change of the body is struck mid-run and followed ([`recovery`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RecoveryParams {
    /// Looks babbled to learn the schema before any change.
    pub learn_looks: usize,
    /// Fresh looks, after each change, the followed schema is judged on.
    pub check_looks: usize,
    /// Looks babbled after the change in each stream (the budget).
    pub after_looks: usize,
    /// Observation streams (seeds) per change.
    pub streams: usize,
    /// The body counts as followed once the schema's error is under this (mm).
    pub under_mm: f64,
    /// Seeds the learning, the checks and the streams.
    pub seed: u64,
    /// How commanded postures are waited for.
    pub settle: Settle,
    /// The links' radius the learning looks keep clear of one another with (m; none: not
    /// checked). They keep the markers in the world's view where it has one.
    pub link_radius: Option<f64>,
    /// The online follower's settings as given; the same follower also runs with its noise
    /// measured from the fit's residuals ([`crate::schema::chain_fit::residual_noise`]).
    pub adapt: AdaptParams,
}

impl Default for RecoveryParams {
    fn default() -> Self {
        RecoveryParams {
            learn_looks: 400,
            check_looks: 60,
            after_looks: 150,
            streams: 5,
            under_mm: 1.0,
            seed: 1,
            settle: Settle::default(),
            link_radius: None,
            adapt: AdaptParams::default(),
        }
    }
}

/// How one follower did over one stream.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Followed {
    /// The followed schema's RMSE on the check looks (mm): at the change, then after each
    /// observation.
    pub error_mm: Vec<f64>,
    /// Observations fed until the error was first under the threshold (0: it never left it);
    /// `None` when it did not get there within the budget.
    pub first_under: Option<usize>,
    /// Times the follower detected a change.
    pub detected: usize,
    /// The part the follower last decided had changed.
    pub kept: Option<ChangedPart>,
}

/// One stream of looks after a change.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RecoveryStream {
    /// The stream's babbling seed.
    pub seed: u64,
    /// Looks babbled (complete or not).
    pub looks: usize,
    /// The follower with its noise measured from the fit.
    pub measured: Followed,
    /// The follower with the noise [`RecoveryParams::adapt`] gives.
    pub given: Followed,
}

/// One change, followed over several streams.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ChangeRecovery {
    /// The change's name.
    pub change: String,
    /// Fresh looks after the change the errors are taken on.
    pub checked: usize,
    /// Each stream.
    pub streams: Vec<RecoveryStream>,
}

/// What [`recovery`] gave.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Recovery {
    /// Complete looks the schema was learnt from.
    pub learnt_from: usize,
    /// The learnt schema's error before any change (mm), on fresh looks.
    pub before_mm: f64,
    /// The noise per axis the fit left in the sightings (mm), the measured follower's where
    /// the world's detector states no covariance.
    pub measured_noise_mm: f64,
    /// Where it does, the factor on those covariances that fits the fit's residuals: the
    /// measured follower takes each sighting with its own covariance so scaled.
    pub stated_scale: Option<f64>,
    /// The given follower's noise (mm).
    pub given_noise_mm: f64,
    /// Each change.
    pub changes: Vec<ChangeRecovery>,
    /// Simulated time in all (s).
    pub sim_seconds: f64,
    /// Wall time in all (s).
    pub wall_seconds: f64,
}

/// Change recovery in a world: learn a chain schema from `params.learn_looks` babbled looks,
/// then for each change (`strike(world, k)` carries change `k` of `names` into the world, each
/// on the body as it was learnt) keep babbling, `params.streams` streams, and follow every
/// complete look with the online follower ([`ChainAdapter`], from the fit's posterior as it
/// stood before the change). After each observation the followed schema is judged against the
/// referee's truth on fresh looks taken after the change. Two followers take the same looks:
/// one expecting the sensor noise `params.adapt` gives, one the noise the fit left
/// (measured from the sightings, not from the truth).
pub fn recovery<W: World + Referee + ?Sized>(
    world: &mut W,
    nominal: &Chain,
    names: &[&str],
    strike: &mut dyn FnMut(&mut W, usize) -> Result<()>,
    params: &RecoveryParams,
    progress: &mut dyn FnMut(&str, usize, usize) -> bool,
) -> Result<Recovery> {
    let p = params;
    if [p.learn_looks, p.check_looks, p.after_looks, p.streams]
        .iter()
        .any(|&v| v == 0 || v > 1_000_000)
        || !(p.under_mm.is_finite() && p.under_mm > 0.0)
    {
        return Err(Error::Invalid(format!(
            "recovery: {} learning, {} check and {} looks after a change, {} streams and {} mm: \
             give 1 to 1,000,000 looks and streams and a positive threshold",
            p.learn_looks, p.check_looks, p.after_looks, p.streams, p.under_mm
        )));
    }
    let t0 = Instant::now();
    world.reset()?;
    let sim0 = world.time();
    let learnt = learn_followers(world, nominal, p, progress)?;
    let before = babble(
        world,
        nominal,
        p.check_looks,
        p.seed ^ 0x5eed_c4ec,
        None,
        &p.settle,
        &mut |i| progress("check", i, p.check_looks),
    )?;
    let before_mm = followed_error(learnt.measured.schema(), &before.observed)?;
    let mut changes = Vec::with_capacity(names.len());
    for (k, name) in names.iter().enumerate() {
        strike(world, k)?;
        changes.push(follow_change(
            world, nominal, &learnt, k, name, p, progress,
        )?);
    }
    Ok(Recovery {
        learnt_from: learnt.looks,
        before_mm,
        measured_noise_mm: learnt.measured_noise_mm,
        stated_scale: learnt.stated_scale,
        given_noise_mm: p.adapt.noise_mm,
        changes,
        sim_seconds: world.time() - sim0,
        wall_seconds: t0.elapsed().as_secs_f64(),
    })
}

/// The two followers of a learnt chain schema, from the fit's posterior.
struct Followers {
    /// Complete looks the schema was learnt from.
    looks: usize,
    /// The noise per axis the fit left in the sightings (mm).
    measured_noise_mm: f64,
    /// Where the world's detector states each sighting's covariance: the factor (on the
    /// variances) that fits it to the residuals the fit left. The measured follower then takes
    /// each sighting with its own covariance so scaled.
    stated_scale: Option<f64>,
    /// Expecting the noise `RecoveryParams::adapt` gives.
    given: ChainAdapter,
    /// Expecting the measured noise.
    measured: ChainAdapter,
}

/// Learns a chain schema from `params.learn_looks` babbled looks and starts both followers
/// from it.
fn learn_followers<W: World + Referee + ?Sized>(
    world: &mut W,
    nominal: &Chain,
    p: &RecoveryParams,
    progress: &mut dyn FnMut(&str, usize, usize) -> bool,
) -> Result<Followers> {
    let check = crate::observe::feasible::LookCheck {
        view: world.view(),
        link_radius: p.link_radius,
    };
    let learn = crate::world::babble_checked(
        world,
        nominal,
        p.learn_looks,
        p.seed,
        &check,
        &p.settle,
        &mut |i| progress("learn", i, p.learn_looks),
    )?;
    let data = &learn.observed.data;
    if data.len() < 2 * nominal.dof() {
        return Err(Error::Invalid(format!(
            "recovery: {} of {} looks saw every marker: too few to learn {} joints from",
            data.len(),
            p.learn_looks,
            nominal.dof()
        )));
    }
    // Each sighting weighed by the covariance the detector states, where it does.
    let stated = (!learn.noise.is_empty()).then_some(learn.noise.as_slice());
    let schema = crate::schema::fit::chain_schema_of_sightings(data, stated, Some(nominal))?;
    let SchemaMap::Chain(chain) = schema.map else {
        unreachable!("a chain fit gives a chain schema")
    };
    let weights = stated
        .map(crate::schema::chain_fit::sighting_weights)
        .transpose()?;
    let obs = crate::schema::chain_fit::Observations {
        q: &data.q,
        x: &data.x,
        weights: weights.as_deref(),
    };
    // Floored: a noiseless camera would leave the filter nothing to weigh its innovations by.
    let measured_noise_mm =
        (crate::schema::chain_fit::residual_noise_of(&chain, obs, chain.n_params())? * 1e3)
            .max(0.01);
    let given = ChainAdapter::after_fit(chain.clone(), p.adapt.clone(), &data.q, &data.x)?;
    let measured = ChainAdapter::after_fit_seen(
        chain,
        AdaptParams {
            noise_mm: measured_noise_mm,
            ..p.adapt.clone()
        },
        obs,
    )?;
    let stated_scale = stated_noise_scale(measured.schema(), data, &learn.noise);
    Ok(Followers {
        looks: data.len(),
        measured_noise_mm,
        stated_scale,
        given,
        measured,
    })
}

/// Change `k` (`name`), already struck: fresh check looks, then `params.streams` streams of
/// looks each followed by both followers.
fn follow_change<W: World + Referee + ?Sized>(
    world: &mut W,
    nominal: &Chain,
    learnt: &Followers,
    k: usize,
    name: &str,
    p: &RecoveryParams,
    progress: &mut dyn FnMut(&str, usize, usize) -> bool,
) -> Result<ChangeRecovery> {
    let after = babble(
        world,
        nominal,
        p.check_looks,
        p.seed ^ (0xc4a9 + k as u64),
        None,
        &p.settle,
        &mut |i| progress(name, i, p.check_looks),
    )?;
    if after.observed.data.is_empty() {
        return Err(Error::Invalid(format!(
            "recovery, {name}: none of {} looks after the change saw every marker",
            p.check_looks
        )));
    }
    let mut streams = Vec::with_capacity(p.streams);
    for s in 0..p.streams as u64 {
        let seed = p.seed.wrapping_mul(1000) + 100 + 10 * k as u64 + s;
        let looks = babble(
            world,
            nominal,
            p.after_looks,
            seed,
            None,
            &p.settle,
            &mut |i| progress(name, i, p.after_looks),
        )?;
        let d = &looks.observed.data;
        streams.push(RecoveryStream {
            seed,
            looks: looks.commanded,
            measured: follow_all(
                &learnt.measured,
                d,
                learnt.stated_scale.map(|k| (looks.noise.as_slice(), k)),
                &after.observed,
                p.under_mm,
            )?,
            given: follow_all(&learnt.given, d, None, &after.observed, p.under_mm)?,
        });
    }
    Ok(ChangeRecovery {
        change: name.to_string(),
        checked: after.observed.data.len(),
        streams,
    })
}

/// A follower fed every look of `d` from `start`, judged on `check` after each; with `noise`,
/// each look with its markers' stated covariances (9 a marker) times the factor given.
fn follow_all(
    start: &ChainAdapter,
    d: &crate::babble::Dataset,
    noise: Option<(&[f64], f64)>,
    check: &crate::observe::Observed,
    under_mm: f64,
) -> Result<Followed> {
    let mut f = start.clone();
    let mut error_mm = vec![followed_error(f.schema(), check)?];
    let (mut detected, mut kept) = (0, None);
    let per_look = 3 * d.meta.points.len() * 3;
    let mut scaled = vec![0.0; per_look];
    for i in 0..d.len() {
        let step = match noise {
            Some((n, k)) if n.len() == d.len() * per_look => {
                for (s, v) in scaled.iter_mut().zip(&n[i * per_look..(i + 1) * per_look]) {
                    *s = k * v;
                }
                f.observe_with_noise(d.joints_of(i), d.positions_of(i), &scaled)?
            }
            _ => f.observe(d.joints_of(i), d.positions_of(i))?,
        };
        detected += usize::from(step.change);
        kept = step.kept.or(kept);
        error_mm.push(followed_error(f.schema(), check)?);
    }
    Ok(Followed {
        first_under: error_mm.iter().position(|e| *e < under_mm),
        error_mm,
        detected,
        kept,
    })
}

/// The factor on the detector's stated covariances (`noise`, 9 a marker and look) that fits
/// them to the residuals `schema` leaves in `data`: the mean squared Mahalanobis distance per
/// axis over the markers within 5σ per axis, grown by N / (N − p) for the schema's p numbers
/// fitted from N coordinates. `None` without stated covariances, or with too few looks.
fn stated_noise_scale(
    schema: &ChainSchema,
    data: &crate::babble::Dataset,
    noise: &[f64],
) -> Option<f64> {
    let m = schema.n_outputs();
    if noise.len() != 3 * m * data.len() || data.is_empty() {
        return None;
    }
    let mut ws = schema.workspace();
    let mut x = vec![0.0; m];
    let mut d2 = Vec::with_capacity(data.len() * m / 3);
    for i in 0..data.len() {
        schema.forward(&mut ws, data.joints_of(i), &mut x);
        let seen = data.positions_of(i);
        for k in 0..m / 3 {
            let c = nalgebra::Matrix3::from_row_slice(&noise[(i * m + 3 * k) * 3..][..9]);
            let e = nalgebra::Vector3::from_fn(|a, _| seen[3 * k + a] - x[3 * k + a]);
            d2.push(e.dot(&(c.try_inverse()? * e)));
        }
    }
    let kept: Vec<f64> = d2.into_iter().filter(|v| *v < 3.0 * 25.0).collect();
    let coordinates = 3.0 * kept.len() as f64;
    let p = schema.n_params() as f64;
    (coordinates > 2.0 * p)
        .then(|| kept.iter().sum::<f64>() / coordinates * coordinates / (coordinates - p))
}

/// A chain schema's RMSE (mm) against the referee's truth at the readings of `check`.
fn followed_error(schema: &ChainSchema, check: &crate::observe::Observed) -> Result<f64> {
    let q = &check.data.q;
    let (n, m) = (schema.dof(), schema.n_outputs());
    if check.truth.len() != q.len() / n.max(1) * m {
        return Err(Error::Invalid(format!(
            "recovery: {} true values for {} looks of {m} coordinates",
            check.truth.len(),
            q.len() / n.max(1)
        )));
    }
    let mut ws = schema.workspace();
    let mut pred = vec![0.0; check.truth.len()];
    for (qi, out) in q.chunks_exact(n).zip(pred.chunks_exact_mut(m)) {
        schema.forward(&mut ws, qi, out);
    }
    Ok(ErrorStats::from_positions(&pred, &check.truth).rmse_mm)
}
