//! Learning the real body by looking: a few babbled looks, a fit, then each batch of looks
//! chosen where the schema is least sure ([`super::active`]) or at random (the comparison), the
//! schema refined after each batch and fitted afresh at each checkpoint.
//!
//! A look is a motion: a frame the camera drops still counts, as it cost the robot the motion.

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::active::{LookParams, next_looks, uniform_in};
use super::camera::Camera;
use super::real_body::RealBody;
use super::{Look, look};
use crate::error::{Error, Result};
use crate::kinematics::Limits;
use crate::schema::ChainSchema;
use crate::schema::chain_fit::{ChainFitParams, ChainShape, Observations, fit_chain, refine_chain};
use crate::schema::uncertainty::Posterior;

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

/// Where the body was looked at and what was seen, kept looks only, with the truth apart.
#[derive(Debug, Clone, Default)]
struct Seen {
    q: Vec<f64>,
    x: Vec<f64>,
    truth: Vec<f64>,
    outlier: Vec<bool>,
    dropped: usize,
}

impl Seen {
    fn obs(&self) -> Observations<'_> {
        Observations {
            q: &self.q,
            x: &self.x,
        }
    }

    fn push(&mut self, q: &[f64], l: Option<Look>) {
        match l {
            Some(l) => {
                self.q.extend_from_slice(q);
                self.x.extend_from_slice(&l.seen);
                self.truth.extend_from_slice(&l.truth);
                self.outlier.push(l.outlier);
            }
            None => self.dropped += 1,
        }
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

/// Learn the real body by looking through `camera`, stopping at each of `checkpoints` (looks,
/// increasing) with the schema fitted to what was seen so far.
pub fn learn_by_looking(
    body: &RealBody,
    camera: &Camera,
    checkpoints: &[usize],
    params: &LookingParams,
) -> Result<LookingRun> {
    let description = ChainSchema::of_chain(&body.nominal)?;
    let shape = ChainShape::of(&description);
    let (n, m) = (description.dof(), description.n_outputs());
    let least = description.n_params().div_ceil(m) + 1;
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
    if checkpoints.windows(2).any(|w| w[0] >= w[1])
        || checkpoints.first().is_some_and(|&c| c < params.initial)
    {
        return Err(Error::Invalid(format!(
            "looking: checkpoints {checkpoints:?} are not increasing from the {} first looks",
            params.initial
        )));
    }
    let limits = match &params.ranges {
        Some(r) => {
            super::active::check_within(r, &body.nominal.limits())?;
            r.clone()
        }
        None => body.nominal.limits(),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut noise = ChaCha8Rng::seed_from_u64(params.seed ^ camera.seed.rotate_left(17) ^ 0x100c);
    let mut ws = body.workspace();
    let mut x = vec![0.0; m];
    let mut seen = Seen::default();
    for _ in 0..params.initial {
        let q = uniform_in(&mut rng, &limits);
        seen.push(&q, look(body, camera, &mut noise, &mut ws, &q, &mut x)?);
    }
    let mut schema = fit_chain(
        &shape,
        seen.obs(),
        Some(&description),
        &params.fit,
        &mut |_, _| true,
    )?
    .schema;
    let mut looks = params.initial;
    let (mut planning, mut planned) = (0.0, 0usize);
    let mut out = Vec::with_capacity(checkpoints.len());
    for &stop in checkpoints {
        while looks < stop {
            let count = params.batch.min(stop - looks);
            let postures = match &params.choice {
                Choice::Random => (0..count).map(|_| uniform_in(&mut rng, &limits)).collect(),
                Choice::Active(lp) => {
                    let t = Instant::now();
                    let posterior = Posterior::of_fit(&schema, &seen.q, &seen.x)?;
                    let lp = LookParams {
                        seed: lp.seed ^ (looks as u64).wrapping_mul(0x9e37_79b9),
                        ..lp.clone()
                    };
                    let chosen = next_looks(&posterior, &limits, None, count, &lp, &|_| true)?;
                    planning += t.elapsed().as_secs_f64();
                    planned += count;
                    chosen.into_iter().map(|c| c.q).collect::<Vec<_>>()
                }
            };
            for q in &postures {
                seen.push(q, look(body, camera, &mut noise, &mut ws, q, &mut x)?);
            }
            looks += count;
            schema = refine_chain(&schema, seen.obs(), &params.fit)?.schema;
        }
        // A fresh fit at each checkpoint, from the schema so far and from random starts, so a
        // basin the refinements sat in does not decide the figure.
        schema = fit_chain(
            &shape,
            seen.obs(),
            Some(&schema),
            &params.fit,
            &mut |_, _| true,
        )?
        .schema;
        let posterior = Posterior::of_fit(&schema, &seen.q, &seen.x)?;
        out.push(Checkpoint {
            looks,
            schema: schema.clone(),
            posterior,
            plan_ms_per_look: if planned > 0 {
                planning / planned as f64 * 1e3
            } else {
                0.0
            },
        });
    }
    debug_assert_eq!(seen.q.len() / n, seen.x.len() / m);
    let kept = seen.outlier.len();
    let mut meta = crate::babble::babbled_meta(
        &body.nominal,
        &crate::babble::BabbleParams {
            samples: kept,
            seed: params.seed,
            ..Default::default()
        },
        looks as u64,
    );
    meta.noise_mm = camera.noise.iter().fold(0.0, |a: f64, b| a.max(*b)) * 1e3;
    Ok(LookingRun {
        checkpoints: out,
        observed: super::Observed {
            data: crate::babble::Dataset {
                meta,
                q: seen.q,
                x: seen.x,
            },
            truth: seen.truth,
            outlier: seen.outlier,
            dropped: seen.dropped,
        },
    })
}
