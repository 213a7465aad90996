//! Learning the real body by looking: a few babbled looks, a fit, then each batch of looks
//! chosen where the schema is least sure ([`super::active`]) or at random (the comparison), the
//! schema refined after each batch and fitted afresh at each checkpoint.
//!
//! A look is a motion: a frame the camera drops still counts, as it cost the robot the motion.

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::active::{LookParams, SightingNoise, next_looks_seen_by, uniform_in};
use super::camera::Camera;
use super::feasible::LookCheck;
use super::look;
use super::real_body::RealBody;
use crate::babble::Dataset;
use crate::error::{Error, Result};
use crate::kinematics::Chain;
use crate::kinematics::Limits;
use crate::schema::chain_fit::{
    ChainFitParams, ChainShape, Observations, check_covariances, fit_chain, fit_chain_map,
    refine_chain_with, residual_noise_of, sighting_weights,
};
use crate::schema::eval::ErrorStats;
use crate::schema::prior::{DescriptionPrior, Tolerance};
use crate::schema::uncertainty::Posterior;
use crate::schema::{ChainSchema, Schema, SchemaMap};

/// How the looks after the first are chosen.
#[derive(Debug, Clone, PartialEq)]
pub enum Choice {
    /// Where the schema is least sure, by these settings.
    Active(LookParams),
    /// Uniformly at random in the limits: babbling.
    Random,
}

/// Settings of learning by looking.
#[derive(Debug, Clone, PartialEq)]
pub struct LookingParams {
    /// Babbled looks before the first fit (at least enough coordinates for the schema's numbers).
    pub initial: usize,
    /// Looks chosen per batch.
    pub batch: usize,
    /// How the looks are chosen.
    pub choice: Choice,
    /// The fits' settings.
    pub fit: ChainFitParams,
    /// Seed of the babbled looks and the camera's noise.
    pub seed: u64,
    /// Where looks may be made and the schema should be good: each joint's range (its limits
    /// when `None`).
    pub ranges: Option<Vec<Limits>>,
    /// How far the robot may be from its description, as its user states it: the fits are then
    /// MAP under the description's prior and the posterior holds it (none: the looks alone).
    pub prior: Option<Tolerance>,
    /// What a posture must pass to be looked from (markers in view, the body clear of
    /// itself); babbled and chosen looks alike.
    pub check: LookCheck,
}

impl LookingParams {
    /// Looks chosen by `choice` after `initial` babbled ones, 5 at a time, the fits and the
    /// looks seeded by `seed`, over the whole range.
    pub fn new(initial: usize, choice: Choice, seed: u64) -> LookingParams {
        LookingParams {
            initial,
            batch: 5,
            choice,
            fit: ChainFitParams {
                seed,
                ..ChainFitParams::default()
            },
            seed,
            ranges: None,
            prior: None,
            check: LookCheck::default(),
        }
    }

    /// Babbled looks enough for a first fit of `chain`'s schema with half as many coordinates
    /// again as its numbers, so a few dropped or wrong looks still leave more than enough, and
    /// at least one and a half a joint: with a marker board (four points a look) the
    /// coordinates alone ask for a handful of postures, and a fit from random starts on so few
    /// can settle in a wrong basin (a Panda's 7 first looks once did, 1 m off).
    pub fn default_initial(chain: &Chain) -> Result<usize> {
        let np = ChainSchema::of_chain(chain)?.n_params();
        Ok((np * 3 / 2)
            .div_ceil(chain.n_outputs())
            .max((3 * chain.dof()).div_ceil(2)))
    }
}

/// The schema at one checkpoint of the looking.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    /// Looks made (motions, dropped frames included).
    pub looks: usize,
    /// The schema fitted to every kept look.
    pub schema: ChainSchema,
    /// Its posterior.
    pub posterior: Posterior,
    /// Mean wall time to choose one look (ms; 0 for random looks).
    pub plan_ms_per_look: f64,
}

/// How a checkpoint's schema does against the truth ([`Checkpoint::judge`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Judged {
    /// RMSE over the whole range against the truth (mm).
    pub rmse_mm: f64,
    /// Share of fresh points whose true error lies within the predicted 95 % radius.
    pub coverage: f64,
    /// Mean predicted 1σ over the fresh points (mm).
    pub predicted_mm: f64,
    /// Mean wall time per chosen look (ms; 0 for random looks).
    pub plan_ms: f64,
}

impl Checkpoint {
    /// How its schema does against the truth on fresh readings `fresh`: its RMSE at the
    /// effector (the first point) over all of them, its band's coverage over the first
    /// `coverage_samples`.
    pub fn judge(&self, fresh: &super::Observed, coverage_samples: usize) -> Result<Judged> {
        let (n, m) = (self.schema.dof(), self.schema.n_outputs());
        let pred = crate::schema::eval::predict_chain(&self.schema, &fresh.data.q);
        let rmse_mm = ErrorStats::from_first_points(&pred, &fresh.truth, m).rmse_mm;
        let k = coverage_samples.min(fresh.data.len());
        let band = super::band_on(
            &self.posterior,
            &fresh.data.q[..k * n],
            &fresh.truth[..k * m],
        )?;
        Ok(Judged {
            rmse_mm,
            coverage: band.coverage,
            predicted_mm: band.mean_sigma_mm,
            plan_ms: self.plan_ms_per_look,
        })
    }
}

/// The fewest looks a fit of `description`'s schema takes: a look more than its numbers need.
fn least_looks(description: &ChainSchema) -> usize {
    description.n_params().div_ceil(description.n_outputs()) + 1
}

/// How far the residual noise of a refined fit may rise over the last fit's before it is
/// fitted afresh: sampling moves it by a few per cent between batches.
const NOISE_ROSE: f64 = 1.5;

/// Learning by looking driven from outside, as a real robot drives it: ask where to look
/// ([`Looker::next`]), move the robot there, hand back what the encoders read and what the camera
/// saw ([`Looker::add`]). The first looks are babbled; after them each batch is chosen where the
/// schema fitted so far is least sure.
#[derive(Debug, Clone)]
pub struct Looker {
    chain: Chain,
    description: ChainSchema,
    prior: Option<DescriptionPrior>,
    limits: Vec<Limits>,
    params: LookingParams,
    rng: ChaCha8Rng,
    /// Looks made, a dropped frame included.
    looks: usize,
    /// The kept looks: readings and seen positions, row-major.
    q: Vec<f64>,
    x: Vec<f64>,
    /// Each kept sighting's covariance (9 a point, m²), while every kept look stated them.
    noise: Option<Vec<f64>>,
    /// The schema fitted so far, and the kept looks it was fitted on.
    schema: Option<(ChainSchema, usize)>,
    /// The noise per axis its residuals leave (m, [`residual_noise_of`]).
    fitted_noise: Option<f64>,
    planning_s: f64,
    planned: usize,
}

impl Looker {
    /// A looker for the description `chain` (the shape of the schema and its limits).
    pub fn new(chain: &Chain, params: LookingParams) -> Result<Looker> {
        let description = ChainSchema::of_chain(chain)?;
        let least = least_looks(&description);
        if params.initial < least {
            return Err(Error::Invalid(format!(
                "looking: {} first looks give too few coordinates for the schema's {} numbers; \
                 give at least {least}",
                params.initial,
                description.n_params()
            )));
        }
        if params.batch == 0 {
            return Err(Error::Invalid("looking: a batch of 0 looks".into()));
        }
        params.fit.validate()?;
        params.check.validate()?;
        if let Choice::Active(lp) = &params.choice {
            lp.validate()?;
        }
        let limits = match &params.ranges {
            Some(r) => {
                super::active::check_within(r, &chain.limits())?;
                r.clone()
            }
            None => chain.limits(),
        };
        let prior = match &params.prior {
            Some(t) => Some(DescriptionPrior::new(chain, t)?),
            None => None,
        };
        Ok(Looker {
            chain: chain.clone(),
            description,
            prior,
            limits,
            rng: ChaCha8Rng::seed_from_u64(params.seed),
            params,
            looks: 0,
            q: Vec::new(),
            x: Vec::new(),
            noise: Some(Vec::new()),
            schema: None,
            fitted_noise: None,
            planning_s: 0.0,
            planned: 0,
        })
    }

    /// Looks made so far, dropped frames included.
    pub fn looks(&self) -> usize {
        self.looks
    }

    /// The postures of the next `count` looks (rad, or m for a prismatic joint), chain order:
    /// babbled while fewer than the first looks were made, or while the camera has kept too
    /// few for a fit (a look more than the schema's numbers need), then chosen.
    pub fn next(&mut self, count: usize) -> Result<Vec<Vec<f64>>> {
        if count == 0 || count > 10_000 {
            return Err(Error::Invalid(format!(
                "looking: {count} looks asked for; ask for 1 to 10000"
            )));
        }
        let lp = match &self.params.choice {
            Choice::Active(lp) if self.looks >= self.params.initial && self.can_fit() => lp.clone(),
            _ => return (0..count).map(|_| self.babbled()).collect(),
        };
        let t = Instant::now();
        let posterior = self.posterior()?;
        let lp = LookParams {
            seed: lp.seed ^ (self.looks as u64).wrapping_mul(0x9e37_79b9),
            ..lp
        };
        let (check, chain, schema) = (&self.params.check, &self.chain, posterior.schema());
        let frame = check.frame_of(chain, Some(schema));
        let accept = |q: &[f64]| check.accepts_placed(chain, Some(schema), frame.as_ref(), q);
        // The detector's stated noise, as the camera's view and the looks so far show it.
        let sighting = match (&self.noise, &check.view) {
            (Some(c), Some(v)) if !c.is_empty() => SightingNoise::fit(&v.camera, &self.x, c),
            _ => None,
        };
        let chosen = next_looks_seen_by(
            &posterior,
            &self.limits,
            None,
            count,
            &lp,
            &accept,
            sighting.as_ref(),
        )?;
        self.planning_s += t.elapsed().as_secs_f64();
        self.planned += count;
        Ok(chosen.into_iter().map(|c| c.q).collect())
    }

    /// A posture drawn uniformly in the ranges that passes the look check, the markers where
    /// the schema so far puts them (the description before a fit).
    fn babbled(&mut self) -> Result<Vec<f64>> {
        const TRIES: usize = 10_000;
        let schema = self.schema.as_ref().map(|(s, _)| s);
        let frame = self.params.check.frame_of(&self.chain, schema);
        for _ in 0..TRIES {
            let q = uniform_in(&mut self.rng, &self.limits);
            if self
                .params
                .check
                .accepts_placed(&self.chain, schema, frame.as_ref(), &q)
            {
                return Ok(q);
            }
        }
        Err(Error::Invalid(format!(
            "looking: none of {TRIES} postures drawn in the ranges passes the look check \
             (markers in view, links clear of one another)"
        )))
    }

    /// Looks kept: those whose frame showed every point.
    pub fn kept(&self) -> usize {
        self.q.len() / self.description.dof()
    }

    /// Whether the kept looks are enough for a fit ([`least_looks`]).
    pub fn can_fit(&self) -> bool {
        self.kept() >= least_looks(&self.description)
    }

    /// Take one look: the encoders' readings `q` and where the camera saw the points (m,
    /// `3·points`), or `None` when it did not see them (the look still counts).
    pub fn add(&mut self, q: &[f64], seen: Option<&[f64]>) -> Result<()> {
        self.add_with_noise(q, seen, None)
    }

    /// [`Looker::add`] with the covariance the camera states for each seen point (9 values a
    /// point, m², row-major, symmetric positive definite), as a depth camera's detector gives
    /// them. While every kept look states them the fits weigh each sighting by its own
    /// (`chain_fit::sighting_weights`); one kept look without them and every sighting weighs
    /// alike.
    pub fn add_with_noise(
        &mut self,
        q: &[f64],
        seen: Option<&[f64]>,
        noise: Option<&[f64]>,
    ) -> Result<()> {
        let (n, m) = (self.description.dof(), self.description.n_outputs());
        if let (Some(_), Some(c)) = (seen, noise) {
            if c.len() != 3 * m {
                return Err(Error::Invalid(format!(
                    "look {}: {} covariance values for {} points ({} values)",
                    self.looks,
                    c.len(),
                    m / 3,
                    3 * m
                )));
            }
            check_covariances(c)
                .map_err(|e| Error::Invalid(format!("look {}: {e}", self.looks)))?;
        }
        if q.len() != n {
            return Err(Error::Invalid(format!(
                "look {}: {} joint readings for a {n}-joint chain",
                self.looks,
                q.len()
            )));
        }
        self.chain
            .check_joints(q)
            .map_err(|e| Error::Invalid(format!("look {}: {e}", self.looks)))?;
        if let Some(x) = seen {
            if x.len() != m {
                return Err(Error::Invalid(format!(
                    "look {}: {} seen coordinates for {} points ({m} coordinates)",
                    self.looks,
                    x.len(),
                    m / 3
                )));
            }
            if let Some(v) = x.iter().find(|v| !v.is_finite()) {
                return Err(Error::Invalid(format!(
                    "look {}: a seen coordinate is not finite ({v})",
                    self.looks
                )));
            }
            self.q.extend_from_slice(q);
            self.x.extend_from_slice(x);
            match (&mut self.noise, noise) {
                (Some(all), Some(c)) => all.extend_from_slice(c),
                (all, _) => *all = None,
            }
        }
        self.looks += 1;
        Ok(())
    }

    /// The kept sightings' weights, where every kept look stated its covariances.
    fn weights(&self) -> Result<Option<Vec<f64>>> {
        match &self.noise {
            Some(c) if !c.is_empty() => Ok(Some(sighting_weights(c)?)),
            _ => Ok(None),
        }
    }

    /// The kept looks, their sightings weighed by `weights` ([`Looker::weights`]).
    fn observations<'a>(&'a self, weights: Option<&'a [f64]>) -> Observations<'a> {
        Observations {
            q: &self.q,
            x: &self.x,
            weights,
        }
    }

    /// The noise per axis a schema leaves in the kept looks (m), infinite when too few.
    fn noise_left(&self, s: &ChainSchema, weights: Option<&[f64]>) -> f64 {
        residual_noise_of(s, self.observations(weights), s.n_params()).unwrap_or(f64::INFINITY)
    }

    /// The schema fitted to the kept looks: refined from the last fit when there is one, else
    /// fitted from the description and random starts. A refinement the new looks contradict
    /// (the noise its residuals leave rose by half: a first fit from few looks can sit in a
    /// wrong basin, and refining cannot leave it) is fitted afresh ([`Looker::refit`]).
    pub fn schema(&mut self) -> Result<&ChainSchema> {
        let kept = self.q.len() / self.description.dof();
        let stale = self.schema.as_ref().is_none_or(|(_, on)| *on != kept);
        if stale {
            let weights = self.weights()?;
            let obs = self.observations(weights.as_deref());
            let prior = self.prior.as_ref();
            let s = match (&self.schema, prior) {
                (Some((s, _)), _) => refine_chain_with(s, obs, &self.params.fit, prior)?.schema,
                (None, Some(p)) => fit_chain_map(obs, None, &self.params.fit, p)?.schema,
                (None, None) => {
                    let shape = ChainShape::of(&self.description);
                    fit_chain(
                        &shape,
                        obs,
                        Some(&self.description),
                        &self.params.fit,
                        &mut |_, _| true,
                    )?
                    .schema
                }
            };
            let noise = self.noise_left(&s, weights.as_deref());
            let rose = self
                .fitted_noise
                .is_some_and(|before| noise > NOISE_ROSE * before);
            self.schema = Some((s, kept));
            self.fitted_noise = Some(noise);
            if rose {
                self.refit()?;
            }
        }
        Ok(&self.schema.as_ref().expect("fitted above").0)
    }

    /// Fit afresh, from the schema so far and from random starts, so a basin the refinements
    /// sat in does not decide what is kept.
    pub fn refit(&mut self) -> Result<&ChainSchema> {
        let warm = self.schema()?.clone();
        let weights = self.weights()?;
        let obs = self.observations(weights.as_deref());
        let s = match &self.prior {
            Some(p) => fit_chain_map(obs, Some(&warm), &self.params.fit, p)?.schema,
            None => {
                let shape = ChainShape::of(&self.description);
                fit_chain(&shape, obs, Some(&warm), &self.params.fit, &mut |_, _| true)?.schema
            }
        };
        self.fitted_noise = Some(self.noise_left(&s, weights.as_deref()));
        self.schema = Some((s, self.q.len() / self.description.dof()));
        Ok(&self.schema.as_ref().expect("fitted above").0)
    }

    /// The posterior of the schema fitted so far.
    pub fn posterior(&mut self) -> Result<Posterior> {
        self.schema()?;
        let (s, _) = self.schema.as_ref().expect("fitted above");
        let weights = self.weights()?;
        let obs = self.observations(weights.as_deref());
        Posterior::of_fit_with(s, obs, self.prior.as_ref())
    }

    /// Mean wall time to choose one look so far (ms; 0 before any was chosen).
    pub fn plan_ms_per_look(&self) -> f64 {
        if self.planned == 0 {
            0.0
        } else {
            self.planning_s / self.planned as f64 * 1e3
        }
    }

    /// Look in batches until `stop` looks are made, `make(looker, count)` making each batch
    /// (asking [`Looker::next`], handing back with [`Looker::add`]), the schema refined after
    /// each; then fit afresh at `stop`.
    pub fn look_until(
        &mut self,
        stop: usize,
        make: &mut dyn FnMut(&mut Looker, usize) -> Result<()>,
    ) -> Result<Checkpoint> {
        while self.looks < stop {
            let count = self.params.batch.min(stop - self.looks);
            make(self, count)?;
            if self.can_fit() {
                self.schema()?;
            }
        }
        if !self.can_fit() {
            return Err(Error::Invalid(format!(
                "looking: {} of {} looks were kept, too few for a fit",
                self.kept(),
                self.looks
            )));
        }
        let schema = self.refit()?.clone();
        Ok(Checkpoint {
            looks: self.looks,
            posterior: self.posterior()?,
            schema,
            plan_ms_per_look: self.plan_ms_per_look(),
        })
    }

    /// The kept looks as a data set (what `babble` writes and `train` reads).
    pub fn dataset(&self) -> Dataset {
        let kept = self.q.len() / self.description.dof();
        let meta = crate::babble::babbled_meta(
            &self.chain,
            &crate::babble::BabbleParams {
                samples: kept,
                seed: self.params.seed,
                ..Default::default()
            },
            self.looks as u64,
        );
        Dataset {
            meta,
            q: self.q.clone(),
            x: self.x.clone(),
        }
    }

    /// The schema fitted so far as a schema file's schema, its posterior recorded.
    pub fn schema_file(&mut self) -> Result<Schema> {
        let s = self.schema()?.clone();
        let data = self.dataset();
        let mut meta = crate::schema::fit::meta_for(&data);
        meta.training = crate::schema::Training::new(crate::schema::SchemaKind::Chain, &data.meta);
        meta.training.record(
            crate::schema::uncertainty::POSTERIOR_KEY,
            serde_json::json!(self.posterior()?.record()),
        );
        Ok(Schema {
            map: SchemaMap::Chain(s),
            meta,
        })
    }
}

/// A run of learning by looking: the schema at each checkpoint and every look made.
#[derive(Debug, Clone)]
pub struct LookingRun {
    /// The schema at each checkpoint.
    pub checkpoints: Vec<Checkpoint>,
    /// The looks kept (what the camera saw, and the truth for scoring), as babbling writes them.
    pub observed: super::Observed,
}

/// Learn the real body by looking through `camera` in the kinematic world, stopping at each of
/// `checkpoints` (looks, increasing) with the schema fitted afresh to what was seen so far.
pub fn learn_by_looking(
    body: &RealBody,
    camera: &Camera,
    checkpoints: &[usize],
    params: &LookingParams,
) -> Result<LookingRun> {
    let mut looker = Looker::new(&body.nominal, params.clone())?;
    if checkpoints.windows(2).any(|w| w[0] >= w[1])
        || checkpoints.first().is_some_and(|&c| c < params.initial)
    {
        return Err(Error::Invalid(format!(
            "looking: checkpoints {checkpoints:?} are not increasing from the {} first looks",
            params.initial
        )));
    }
    let m = body.nominal.n_outputs();
    let mut noise = ChaCha8Rng::seed_from_u64(params.seed ^ camera.seed.rotate_left(17) ^ 0x100c);
    let mut ws = body.workspace();
    let mut x = vec![0.0; m];
    let (mut truth, mut outlier, mut dropped) = (Vec::new(), Vec::new(), 0);
    let mut make = |looker: &mut Looker, count: usize| -> Result<()> {
        for q in looker.next(count)? {
            let l = look(body, camera, &mut noise, &mut ws, &q, &mut x)?;
            looker.add(&q, l.as_ref().map(|l| l.seen.as_slice()))?;
            match l {
                Some(l) => {
                    truth.extend_from_slice(&l.truth);
                    outlier.push(l.outlier);
                }
                None => dropped += 1,
            }
        }
        Ok(())
    };
    make(&mut looker, params.initial)?;
    let mut out = Vec::with_capacity(checkpoints.len());
    for &stop in checkpoints {
        out.push(looker.look_until(stop, &mut make)?);
    }
    let mut data = looker.dataset();
    data.meta.noise_mm = camera.noise.iter().fold(0.0, |a: f64, b| a.max(*b)) * 1e3;
    Ok(LookingRun {
        checkpoints: out,
        observed: super::Observed {
            data,
            truth,
            outlier,
            dropped,
        },
    })
}
