//! Recovery after a change, looking where it tells: the real iCub and the Panda with its tool
//! learnt from chosen looks, then changed (a tool, a bend, a slip; "no change" as the control)
//! and followed online look by look in the kinematic world, through the real-body reports'
//! camera. The looks after the change are babbled at random or chosen where the follower learns
//! most ([`crate::observe::active::next_look_following`]); both see the same camera noise.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::Progress;
use super::looks::BODIES;
use crate::babble::{BabbleParams, babble};
use crate::error::{Error, Result};
use crate::observe::active::{LookParams, next_look_following, uniform_in};
use crate::observe::camera::Camera;
use crate::observe::look;
use crate::observe::looking::{Choice, LookingParams, learn_by_looking};
use crate::observe::real_body::RealBody;
use crate::schema::ChainSchema;
use crate::schema::adapt::{AdaptParams, ChainAdapter, ChangedPart};
use crate::schema::eval::ErrorStats;
use crate::tasks::on_real_body::Change;

/// What the report runs.
#[derive(Debug, Clone)]
pub struct RecoveryLooksConfig {
    /// Looks (chosen, after the first babbled ones) the schema is learnt from before any change.
    pub learn_looks: usize,
    /// Looks after the change in each stream (a dropped frame still counts).
    pub after_looks: usize,
    /// Streams (seeds) per change and choice.
    pub streams: u64,
    /// Fixed fresh whole-range readings the followed schema is judged on after each look.
    pub check_postures: usize,
    /// The body counts as followed once the schema's error is under this (mm).
    pub under_mm: f64,
    /// The choice of looks after the change (its candidates; the seed is the stream's).
    pub look: LookParams,
    /// The online follower's settings (its noise is the camera's, 2 mm; small changes on; "as
    /// before" runs it with them off).
    pub adapt: AdaptParams,
    /// The folder of the example body and camera files.
    pub examples: std::path::PathBuf,
    /// A marker board on each body's effector (mm; [`RealBody::with_marker_board`]): four
    /// points a look. The error is judged at the effector.
    pub board_mm: Option<f64>,
}

impl Default for RecoveryLooksConfig {
    fn default() -> Self {
        RecoveryLooksConfig {
            learn_looks: 200,
            after_looks: 50,
            streams: 20,
            check_postures: 200,
            under_mm: 1.0,
            look: LookParams {
                candidates: 300,
                ..LookParams::default()
            },
            adapt: AdaptParams {
                small_changes: true,
                ..AdaptParams::default()
            },
            examples: "examples/real".into(),
            board_mm: None,
        }
    }
}

impl RecoveryLooksConfig {
    /// Small sizes, to check the pipeline in seconds.
    pub fn quick(mut self) -> Self {
        self.learn_looks = 100;
        self.after_looks = 30;
        self.streams = 3;
        self.check_postures = 60;
        self.look.candidates = 100;
        self
    }
}

/// One stream after a change.
#[derive(Debug, Clone, PartialEq)]
pub struct Stream {
    /// The followed schema's RMSE on the check readings (mm): at the change, then after each look.
    pub error_mm: Vec<f64>,
    /// Looks until the error was first under the threshold (0: it never left it); `None` when
    /// not within the stream.
    pub first_under: Option<usize>,
    /// Times the follower detected a change.
    pub detected: usize,
    /// The part the follower last decided had changed.
    pub kept: Option<ChangedPart>,
}

/// How one set of streams is followed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Way {
    /// The follower without small changes (`AdaptParams::small_changes` off: rigid motions
    /// and the tool, found by the CUSUM), looks at random: the follower as it was.
    Plain,
    /// The follower, looks babbled uniformly in the limits.
    Random,
    /// The follower, looks chosen where it learns most.
    Active,
    /// The follower told at the change which part changed
    /// ([`ChainAdapter::expect_change`]), looks at random: what the looks alone allow.
    Told,
}

impl Way {
    /// The ways, in the report's order.
    pub const ALL: [Way; 4] = [Way::Plain, Way::Random, Way::Active, Way::Told];

    /// The way's name in the tables.
    pub fn name(self) -> &'static str {
        match self {
            Way::Plain => "as before",
            Way::Random => "random",
            Way::Active => "active",
            Way::Told => "told",
        }
    }
}

/// One change, over the streams, each way.
#[derive(Debug, Clone)]
pub struct ChangeLooks {
    /// The change's name.
    pub change: &'static str,
    /// Per way (in [`Way::ALL`] order; "told" left out for "no change"), its streams.
    pub ways: Vec<(Way, Vec<Stream>)>,
}

/// One body.
#[derive(Debug, Clone)]
pub struct BodyRecovery {
    /// The body's label.
    pub label: &'static str,
    /// Looks the schema was learnt from.
    pub learnt_from: usize,
    /// The learnt schema's error before any change (mm).
    pub before_mm: f64,
    /// Each change ("no change" first).
    pub changes: Vec<ChangeLooks>,
    /// Mean wall time to choose one look after a change (ms, with the streams running side by
    /// side).
    pub plan_ms: f64,
}

/// Everything the report shows.
#[derive(Debug, Clone)]
pub struct RecoveryLooksResults {
    /// Per body.
    pub bodies: Vec<BodyRecovery>,
    /// Worker threads.
    pub threads: usize,
    /// Wall time in all (s).
    pub wall_s: f64,
}

/// Over streams: the median and the largest of the looks to get under the threshold (`None`:
/// not within the stream; a stream that never does counts as more than any that does), and how
/// many never did.
pub fn looks_to_recover(streams: &[Stream]) -> (Option<usize>, Option<usize>, usize) {
    let mut v: Vec<usize> = streams
        .iter()
        .map(|s| s.first_under.unwrap_or(usize::MAX))
        .collect();
    v.sort_unstable();
    let some = |x: usize| (x != usize::MAX).then_some(x);
    let never = v.iter().filter(|x| **x == usize::MAX).count();
    match v.len() {
        0 => (None, None, 0),
        n => (some(v[n / 2]), some(v[n - 1]), never),
    }
}

/// A schema's RMSE (mm) at its effector (the first point) against `truth` at the readings
/// `check_q`.
fn error_of(s: &ChainSchema, check_q: &[f64], truth: &[f64]) -> f64 {
    let (n, m) = (s.dof(), s.n_outputs());
    let mut ws = s.workspace();
    let mut pred = vec![0.0; truth.len()];
    for (q, out) in check_q.chunks_exact(n).zip(pred.chunks_exact_mut(m)) {
        s.forward(&mut ws, q, out);
    }
    ErrorStats::from_first_points(&pred, truth, m).rmse_mm
}

/// Where a perfect camera at `camera`'s pose sees `body`'s points at each reading of `check_q`.
fn truth_at(body: &RealBody, camera: &Camera, check_q: &[f64]) -> Result<Vec<f64>> {
    let (n, m) = (body.nominal.dof(), body.nominal.n_outputs());
    let clean = camera.clean();
    let mut ws = body.workspace();
    let mut x = vec![0.0; m];
    let mut truth = Vec::with_capacity(check_q.len() / n * m);
    for q in check_q.chunks_exact(n) {
        body.positions(&mut ws, q, &mut x)?;
        for p in x.chunks_exact(3) {
            truth.extend_from_slice(&clean.ideal(p));
        }
    }
    Ok(truth)
}

/// What one stream needs: the changed body, its truth on the check readings, the follower as
/// it stood at the change.
struct Struck<'a> {
    body: &'a RealBody,
    camera: &'a Camera,
    start: &'a ChainAdapter,
    /// The follower without small changes.
    plain: &'a ChainAdapter,
    /// The part the change moved, as the follower names it.
    part: Option<ChangedPart>,
    check_q: &'a [f64],
    truth: &'a [f64],
}

/// One stream of `cfg.after_looks` looks after the change, followed `way` (seeded by `seed`;
/// the camera's noise stream is the same every way). Returns it and the wall time spent
/// choosing (s).
fn follow_stream(
    s: &Struck,
    cfg: &RecoveryLooksConfig,
    seed: u64,
    way: Way,
) -> Result<(Stream, f64)> {
    let limits = s.body.nominal.limits();
    let m = s.body.nominal.n_outputs();
    let mut f = match way {
        Way::Plain => s.plain.clone(),
        _ => s.start.clone(),
    };
    if way == Way::Told
        && let Some(part) = s.part
    {
        f.expect_change(&[part])?;
    }
    let active = way == Way::Active;
    let mut pick = ChaCha8Rng::seed_from_u64(seed);
    let mut noise = ChaCha8Rng::seed_from_u64(seed ^ s.camera.seed.rotate_left(17) ^ 0x7ec0);
    let mut ws = s.body.workspace();
    let mut x = vec![0.0; m];
    let mut error_mm = vec![error_of(f.schema(), s.check_q, s.truth)];
    let (mut detected, mut kept, mut planning) = (0, None, 0.0);
    for i in 0..cfg.after_looks {
        let q = if active {
            let t = std::time::Instant::now();
            // A board's markers are seen to learn the effector, where the error is judged.
            let lp = LookParams {
                seed: seed.wrapping_mul(1000).wrapping_add(i as u64),
                focus_points: if cfg.board_mm.is_some() {
                    vec![0]
                } else {
                    Vec::new()
                },
                ..cfg.look.clone()
            };
            let q = next_look_following(&f, &limits, &lp, &|_| true)?;
            planning += t.elapsed().as_secs_f64();
            q
        } else {
            uniform_in(&mut pick, &limits)
        };
        if let Some(l) = look(s.body, s.camera, &mut noise, &mut ws, &q, &mut x)? {
            let step = f.observe(&q, &l.seen)?;
            detected += usize::from(step.change);
            kept = step.kept.or(kept);
        }
        error_mm.push(error_of(f.schema(), s.check_q, s.truth));
    }
    let first_under = error_mm.iter().position(|e| *e < cfg.under_mm);
    Ok((
        Stream {
            error_mm,
            first_under,
            detected,
            kept,
        },
        planning,
    ))
}

/// One body: learnt, then each change followed over the streams both ways.
fn body_recovery(
    cfg: &RecoveryLooksConfig,
    camera: &Camera,
    label: &'static str,
    file: &str,
    log: Progress,
) -> Result<BodyRecovery> {
    let body = RealBody::load(&cfg.examples.join(file))?;
    let body = match cfg.board_mm {
        Some(mm) => body.with_marker_board(mm)?,
        None => body,
    };
    let initial = LookingParams::default_initial(&body.nominal)?;
    if cfg.learn_looks < initial {
        return Err(Error::Invalid(format!(
            "recovery looks: {} looks to learn from, fewer than the {initial} babbled first",
            cfg.learn_looks
        )));
    }
    let params = LookingParams::new(initial, Choice::Active(cfg.look.clone()), 1);
    let run = learn_by_looking(&body, camera, &[cfg.learn_looks], &params)?;
    let schema = run.checkpoints[0].schema.clone();
    let data = &run.observed.data;
    let start = ChainAdapter::after_fit(schema.clone(), cfg.adapt.clone(), &data.q, &data.x)?;
    let plain_params = AdaptParams {
        small_changes: false,
        ..cfg.adapt.clone()
    };
    let plain = ChainAdapter::after_fit(schema.clone(), plain_params, &data.q, &data.x)?;
    let check_q = babble(
        &body.nominal,
        &BabbleParams {
            samples: cfg.check_postures,
            seed: 77,
            ..BabbleParams::default()
        },
    )?
    .q;
    let before_mm = error_of(&schema, &check_q, &truth_at(&body, camera, &check_q)?);
    log(&format!(
        "{label}: learnt from {} looks, {before_mm:.3} mm before any change",
        cfg.learn_looks
    ));
    let mut changes = Vec::new();
    let mut planning = (0.0, 0usize);
    for (k, (name, change)) in super::world::world_changes(label).into_iter().enumerate() {
        let mut changed = body.clone();
        if let Some(c) = &change {
            c.apply(&mut changed)?;
        }
        let truth = truth_at(&changed, camera, &check_q)?;
        let part = change.as_ref().map(|c| match *c {
            Change::Grasp(_) => ChangedPart::Tool,
            // The link before joint j turns about the joint before it.
            Change::Bend { joint, .. } => ChangedPart::Turned(joint.saturating_sub(1)),
            Change::Slip { joint, .. } => ChangedPart::Slipped(joint),
        });
        let struck = Struck {
            body: &changed,
            camera,
            start: &start,
            plain: &plain,
            part,
            check_q: &check_q,
            truth: &truth,
        };
        let ways: Vec<Way> = Way::ALL
            .into_iter()
            .filter(|w| *w != Way::Told || part.is_some())
            .collect();
        let jobs: Vec<(u64, Way)> = (0..cfg.streams)
            .flat_map(|s| ways.iter().map(move |w| (s, *w)))
            .collect();
        let done: Vec<(Stream, f64)> = jobs
            .par_iter()
            .map(|&(s, way)| follow_stream(&struck, cfg, 1000 + 100 * k as u64 + s, way))
            .collect::<Result<_>>()?;
        let mut by_way: Vec<(Way, Vec<Stream>)> = ways.iter().map(|w| (*w, Vec::new())).collect();
        for ((_, way), (stream, spent)) in jobs.iter().zip(done) {
            if *way == Way::Active {
                planning.0 += spent;
                planning.1 += cfg.after_looks;
            }
            if let Some(v) = by_way.iter_mut().find(|v| v.0 == *way) {
                v.1.push(stream);
            }
        }
        let line = by_way
            .iter()
            .map(|(w, v)| {
                let (med, worst, never) = looks_to_recover(v);
                let alarms: usize = v.iter().map(|s| s.detected).sum();
                format!(
                    "{}: median {med:?}, worst {worst:?}, {never} never, {alarms} alarms",
                    w.name()
                )
            })
            .collect::<Vec<_>>()
            .join("; ");
        log(&format!("{label}, {name}: {line}"));
        changes.push(ChangeLooks {
            change: name,
            ways: by_way,
        });
    }
    Ok(BodyRecovery {
        label,
        learnt_from: cfg.learn_looks,
        before_mm,
        changes,
        plan_ms: planning.0 * 1e3 / planning.1.max(1) as f64,
    })
}

/// The report's experiments: each body learnt, changed and followed, looks after the change at
/// random and chosen.
pub fn recovery_looks(cfg: &RecoveryLooksConfig, log: Progress) -> Result<RecoveryLooksResults> {
    if [cfg.learn_looks, cfg.after_looks, cfg.check_postures]
        .iter()
        .any(|&v| v == 0 || v > 1_000_000)
        || cfg.streams == 0
        || cfg.streams > 10_000
        || !(cfg.under_mm.is_finite() && cfg.under_mm > 0.0)
    {
        return Err(Error::Invalid(format!(
            "recovery looks: {} learning looks, {} after a change, {} check readings, {} \
             streams and {} mm: give 1 to 1,000,000 looks, 1 to 10,000 streams and a positive \
             threshold",
            cfg.learn_looks, cfg.after_looks, cfg.check_postures, cfg.streams, cfg.under_mm
        )));
    }
    cfg.adapt.validate()?;
    let t = std::time::Instant::now();
    let camera = Camera::load(&cfg.examples.join("camera-2deg-20mm.toml"))?;
    let mut bodies = Vec::new();
    for (label, file, _) in BODIES {
        bodies.push(body_recovery(cfg, &camera, label, file, log)?);
    }
    Ok(RecoveryLooksResults {
        bodies,
        threads: rayon::current_num_threads(),
        wall_s: t.elapsed().as_secs_f64(),
    })
}
