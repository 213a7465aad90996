//! Fewer looks: the real iCub and the Panda with its unknown tool learnt from looks chosen where
//! the schema is least sure, beside looks babbled at random, through the same camera, from the
//! looks alone and under the description's prior (the tolerances its user states, right and
//! mis-stated); how often the true error lies inside the schema's own 95 % band; how long a
//! choice takes.

use rayon::prelude::*;

use super::Progress;
use crate::error::Result;
use crate::observe::active::{LookParams, next_looks};
use crate::observe::babble_seen;
use crate::observe::camera::Camera;
pub use crate::observe::looking::Judged;
use crate::observe::looking::{Choice, LookingParams, learn_by_looking};
use crate::observe::real_body::RealBody;
use crate::schema::chain_fit::Observations;
use crate::schema::prior::{DescriptionPrior, Tolerance};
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
    /// Factors of the stated tolerance tried as mis-stated priors (active looks).
    pub misstated: Vec<f64>,
    /// Looks at which the mis-stated priors are judged.
    pub misstated_size: usize,
    /// A marker board on each body's effector ([`RealBody::with_marker_board`], mm): four
    /// points a look instead of one. The error is still judged at the effector.
    pub board_mm: Option<f64>,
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
            misstated: vec![0.5, 2.0],
            misstated_size: 50,
            board_mm: None,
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

/// The bodies: their label, file under the examples, and the tolerances their user states
/// (1σ: encoder zeros, origins' translations and rotations), the learner's only knowledge of
/// how far the robot is from its description.
pub const BODIES: [(&str, &str, Tolerance); 2] = [
    (
        "iCub right arm + torso",
        "icub-real.toml",
        Tolerance {
            zero_offset_deg: 0.5,
            zero_offset_mm: 0.0,
            origin_mm: 2.0,
            origin_deg: 0.3,
        },
    ),
    (
        "Panda with a tool",
        "panda-with-tool.toml",
        Tolerance {
            zero_offset_deg: 0.3,
            zero_offset_mm: 0.0,
            origin_mm: 2.0,
            origin_deg: 0.3,
        },
    ),
];

/// The runs at every size: how the looks are chosen, and whether the fit has the prior.
pub const RUNS: [&str; 4] = ["active", "random", "active, prior", "random, prior"];

/// One body: per size, the runs over the seeds.
#[derive(Debug, Clone)]
pub struct BodyLooks {
    /// The body's label.
    pub label: &'static str,
    /// Babbled looks before the first fit.
    pub initial: usize,
    /// The tolerance stated for the prior.
    pub tolerance: Tolerance,
    /// Per size: the size, then per seed the runs in [`RUNS`]' order.
    pub sizes: Vec<(usize, Vec<[Judged; 4]>)>,
    /// Per mis-stated factor of the tolerance: the factor and, per seed, the active run with
    /// that prior at `misstated_size` looks.
    pub misstated: Vec<(f64, Vec<Judged>)>,
    /// Wall time to choose one look of a batch, alone on the machine: the posterior of a fit
    /// to the first babbled looks and the choice (ms; median of several batches), without and
    /// with the prior.
    pub plan_ms_alone: [f64; 2],
}

/// Everything the report shows.
#[derive(Debug, Clone)]
pub struct LooksResults {
    /// Per body.
    pub bodies: Vec<BodyLooks>,
    /// Worker threads.
    pub threads: usize,
}

/// One body over the seeds.
fn body_looks(
    cfg: &LooksConfig,
    camera: &Camera,
    (label, file, tolerance): (&'static str, &str, Tolerance),
    log: Progress,
) -> Result<BodyLooks> {
    let body = RealBody::load(&cfg.examples.join(file))?;
    let (body, cfg) = match cfg.board_mm {
        // The board's markers are seen to learn the effector: it alone is the looks' focus.
        Some(mm) => {
            let mut c = cfg.clone();
            c.look.focus_points = vec![0];
            (body.with_marker_board(mm)?, c)
        }
        None => (body, cfg.clone()),
    };
    let cfg = &cfg;
    let initial = LookingParams::default_initial(&body.nominal)?;
    // The real-body report's whole-range readings, seen by a perfect camera at the camera's pose.
    let fresh = babble_seen(&body, &camera.clean(), cfg.eval_samples, 9, None)?;
    let run = |seed: u64, active: bool, prior: Option<Tolerance>, sizes: &[usize]| {
        let choice = if active {
            Choice::Active(LookParams {
                seed,
                ..cfg.look.clone()
            })
        } else {
            Choice::Random
        };
        let params = LookingParams {
            batch: cfg.batch,
            prior,
            ..LookingParams::new(initial, choice, seed)
        };
        let cps = learn_by_looking(&body, camera, sizes, &params)?.checkpoints;
        cps.iter()
            .map(|c| c.judge(&fresh, cfg.coverage_samples))
            .collect::<Result<Vec<_>>>()
    };
    type Seed = (Vec<[Judged; 4]>, Vec<Judged>);
    let per_seed: Vec<Seed> = (0..cfg.seeds)
        .into_par_iter()
        .map(|seed| -> Result<Seed> {
            let t = Some(tolerance);
            let r = [
                run(seed, true, None, &cfg.sizes)?,
                run(seed, false, None, &cfg.sizes)?,
                run(seed, true, t, &cfg.sizes)?,
                run(seed, false, t, &cfg.sizes)?,
            ];
            let sizes = (0..cfg.sizes.len())
                .map(|k| [r[0][k], r[1][k], r[2][k], r[3][k]])
                .collect();
            let mis = cfg
                .misstated
                .iter()
                .map(|&f| Ok(run(seed, true, Some(tolerance.scaled(f)), &[cfg.misstated_size])?[0]))
                .collect::<Result<_>>()?;
            Ok((sizes, mis))
        })
        .collect::<Result<_>>()?;
    let med = |v: Vec<f64>| {
        let mut v = v;
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let sizes = cfg
        .sizes
        .iter()
        .enumerate()
        .map(|(k, &n)| {
            let runs: Vec<[Judged; 4]> = per_seed.iter().map(|(s, _)| s[k]).collect();
            let line: Vec<String> = RUNS
                .iter()
                .enumerate()
                .map(|(i, name)| {
                    format!(
                        "{name} {:.3} mm ({:.1} %)",
                        med(runs.iter().map(|r| r[i].rmse_mm).collect()),
                        100.0 * med(runs.iter().map(|r| r[i].coverage).collect())
                    )
                })
                .collect();
            log(&format!(
                "{label}: {n} looks: {} (medians; band coverage)",
                line.join(", ")
            ));
            (n, runs)
        })
        .collect();
    let misstated = cfg
        .misstated
        .iter()
        .enumerate()
        .map(|(i, &f)| (f, per_seed.iter().map(|(_, m)| m[i]).collect()))
        .collect();
    let prior = DescriptionPrior::new(&body.nominal, &tolerance)?;
    let plan_ms_alone = [
        plan_alone(&body, camera, initial, cfg, None)?,
        plan_alone(&body, camera, initial, cfg, Some(&prior))?,
    ];
    log(&format!(
        "{label}: {:.1} ms to choose a look alone ({:.1} ms with the prior)",
        plan_ms_alone[0], plan_ms_alone[1]
    ));
    Ok(BodyLooks {
        label,
        initial,
        tolerance,
        sizes,
        misstated,
        plan_ms_alone,
    })
}

/// The wall time (ms) to choose one look of a batch after the first babbled looks: the
/// posterior (with the prior, if given) and the choice, one batch at a time with nothing else
/// running; median of 7.
fn plan_alone(
    body: &RealBody,
    camera: &Camera,
    initial: usize,
    cfg: &LooksConfig,
    prior: Option<&DescriptionPrior>,
) -> Result<f64> {
    let seen = babble_seen(body, camera, initial, 5, None)?;
    let s = crate::schema::fit::chain_schema_of(&seen.data, Some(&body.nominal))?;
    let chain = s.chain_schema()?;
    let limits = body.nominal.limits();
    let mut times: Vec<f64> = (0..7)
        .map(|k| -> Result<f64> {
            let t = std::time::Instant::now();
            let p = Posterior::of_fit_with(
                chain,
                Observations::new(&seen.data.q, &seen.data.x),
                prior,
            )?;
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
    for b in BODIES {
        bodies.push(body_looks(cfg, &camera, b, log)?);
    }
    Ok(LooksResults {
        bodies,
        threads: rayon::current_num_threads(),
    })
}
