//! Fewer looks: the real iCub and the Panda with its unknown tool learnt from looks chosen where
//! the schema is least sure, beside looks babbled at random, through the same camera; how often
//! the true error lies inside the schema's own 95 % band; how long a choice takes.

use rayon::prelude::*;

use super::Progress;
use crate::error::Result;
use crate::observe::active::{LookParams, next_looks};
use crate::observe::camera::Camera;
use crate::observe::looking::{Checkpoint, Choice, LookingParams, learn_by_looking};
use crate::observe::real_body::RealBody;
use crate::observe::{Observed, babble_seen, band_on};
use crate::schema::eval::ErrorStats;
use crate::schema::uncertainty::Posterior;

/// What the report runs.
#[derive(Debug, Clone)]
pub struct LooksConfig {
    /// Looks at which each schema is fitted and judged.
    pub sizes: Vec<usize>,
    /// Seeds (one run of each choice per seed).
    pub seeds: u64,
    /// Fresh readings over the whole range each schema is scored on.
    pub eval_samples: usize,
    /// Fresh readings the 95 % band is checked on, per seed and size.
    pub coverage_samples: usize,
    /// Looks chosen per batch.
    pub batch: usize,
    /// The choice's settings.
    pub look: LookParams,
    /// The folder of the example body and camera files.
    pub examples: std::path::PathBuf,
}

impl Default for LooksConfig {
    fn default() -> Self {
        LooksConfig {
            sizes: vec![50, 100, 200],
            seeds: 20,
            eval_samples: 5000,
            coverage_samples: 200,
            batch: 5,
            look: LookParams::default(),
            examples: "examples/real".into(),
        }
    }
}

impl LooksConfig {
    /// Small sizes, to check the pipeline in seconds.
    pub fn quick(mut self) -> Self {
        self.sizes = vec![50, 100];
        self.seeds = 3;
        self.eval_samples = 1000;
        self.coverage_samples = 100;
        self.look.candidates = 300;
        self
    }
}

/// The bodies: their label and file under the examples.
pub const BODIES: [(&str, &str); 2] = [
    ("iCub right arm + torso", "icub-real.toml"),
    ("Panda with a tool", "panda-with-tool.toml"),
];

/// One choice's schema at one size, for one seed.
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

/// One body: per size, the active and random runs over the seeds.
#[derive(Debug, Clone)]
pub struct BodyLooks {
    /// The body's label.
    pub label: &'static str,
    /// Babbled looks before the first fit.
    pub initial: usize,
    /// Per size: the size, then per seed the active and the random run.
    pub sizes: Vec<(usize, Vec<(Judged, Judged)>)>,
    /// Wall time to choose one look of a batch, alone on the machine: the posterior of a fit
    /// to the first babbled looks and the choice (ms; median of several batches).
    pub plan_ms_alone: f64,
}

/// Everything the report shows.
#[derive(Debug, Clone)]
pub struct LooksResults {
    /// Per body.
    pub bodies: Vec<BodyLooks>,
    /// Worker threads.
    pub threads: usize,
}

/// How a checkpoint's schema does against the truth on fresh readings `fresh`: its RMSE over
/// all of them, its band's coverage over the first `cfg.coverage_samples`.
fn judge(c: &Checkpoint, fresh: &Observed, cfg: &LooksConfig) -> Result<Judged> {
    let (n, m) = (c.schema.dof(), c.schema.n_outputs());
    let rmse_mm =
        ErrorStats::from_positions(&forward_all(&c.schema, &fresh.data.q), &fresh.truth).rmse_mm;
    let k = cfg.coverage_samples.min(fresh.data.len());
    let band = band_on(&c.posterior, &fresh.data.q[..k * n], &fresh.truth[..k * m])?;
    Ok(Judged {
        rmse_mm,
        coverage: band.coverage,
        predicted_mm: band.mean_sigma_mm,
        plan_ms: c.plan_ms_per_look,
    })
}

/// The schema's positions at every posture of `q` (row-major).
fn forward_all(s: &crate::schema::ChainSchema, q: &[f64]) -> Vec<f64> {
    let (n, m) = (s.dof(), s.n_outputs());
    let mut ws = s.workspace();
    let mut out = vec![0.0; q.len() / n * m];
    for (q, x) in q.chunks_exact(n).zip(out.chunks_exact_mut(m)) {
        s.forward(&mut ws, q, x);
    }
    out
}

/// One body over the seeds.
fn body_looks(
    cfg: &LooksConfig,
    camera: &Camera,
    label: &'static str,
    file: &str,
    log: Progress,
) -> Result<BodyLooks> {
    let body = RealBody::load(&cfg.examples.join(file))?;
    let initial = LookingParams::default_initial(&body.nominal)?;
    // The real-body report's whole-range readings, seen by a perfect camera at the camera's pose.
    let fresh = babble_seen(&body, &camera.clean(), cfg.eval_samples, 9, None)?;
    let run = |seed: u64, choice: Choice| {
        let params = LookingParams {
            batch: cfg.batch,
            ..LookingParams::new(initial, choice, seed)
        };
        let cps = learn_by_looking(&body, camera, &cfg.sizes, &params)?.checkpoints;
        cps.iter()
            .map(|c| judge(c, &fresh, cfg))
            .collect::<Result<Vec<_>>>()
    };
    let per_seed: Vec<(Vec<Judged>, Vec<Judged>)> = (0..cfg.seeds)
        .into_par_iter()
        .map(|seed| -> Result<_> {
            let look = LookParams {
                seed,
                ..cfg.look.clone()
            };
            Ok((run(seed, Choice::Active(look))?, run(seed, Choice::Random)?))
        })
        .collect::<Result<_>>()?;
    let sizes = cfg
        .sizes
        .iter()
        .enumerate()
        .map(|(k, &n)| {
            let runs: Vec<(Judged, Judged)> = per_seed.iter().map(|(a, r)| (a[k], r[k])).collect();
            let med = |f: &dyn Fn(&(Judged, Judged)) -> f64| {
                let mut v: Vec<f64> = runs.iter().map(f).collect();
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            log(&format!(
                "{label}: {n} looks: active {:.3} mm, random {:.3} mm (medians); 95 % band \
                 holds {:.1} % / {:.1} %",
                med(&|r| r.0.rmse_mm),
                med(&|r| r.1.rmse_mm),
                100.0 * med(&|r| r.0.coverage),
                100.0 * med(&|r| r.1.coverage),
            ));
            (n, runs)
        })
        .collect();
    let plan_ms_alone = plan_alone(&body, camera, initial, cfg)?;
    log(&format!(
        "{label}: {plan_ms_alone:.1} ms to choose a look, alone"
    ));
    Ok(BodyLooks {
        label,
        initial,
        sizes,
        plan_ms_alone,
    })
}

/// The wall time (ms) to choose one look of a batch after the first babbled looks: the
/// posterior and the choice, one batch at a time with nothing else running; median of 7.
fn plan_alone(body: &RealBody, camera: &Camera, initial: usize, cfg: &LooksConfig) -> Result<f64> {
    let seen = babble_seen(body, camera, initial, 5, None)?;
    let s = crate::schema::fit::chain_schema_of(&seen.data, Some(&body.nominal))?;
    let chain = s.chain_schema()?;
    let limits = body.nominal.limits();
    let mut times: Vec<f64> = (0..7)
        .map(|k| -> Result<f64> {
            let t = std::time::Instant::now();
            let p = Posterior::of_fit(chain, &seen.data.q, &seen.data.x)?;
            let lp = LookParams {
                seed: k,
                ..cfg.look.clone()
            };
            next_looks(&p, &limits, None, cfg.batch, &lp, &|_| true)?;
            Ok(t.elapsed().as_secs_f64() * 1e3 / cfg.batch as f64)
        })
        .collect::<Result<_>>()?;
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

/// The report's experiments: each body learnt by active and random looks over the seeds.
pub fn looks(cfg: &LooksConfig, log: Progress) -> Result<LooksResults> {
    let camera = Camera::load(&cfg.examples.join("camera-2deg-20mm.toml"))?;
    let mut bodies = Vec::new();
    for (label, file) in BODIES {
        bodies.push(body_looks(cfg, &camera, label, file, log)?);
    }
    Ok(LooksResults {
        bodies,
        threads: rayon::current_num_threads(),
    })
}
