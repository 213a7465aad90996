//! The whole sense–act loop through any [`World`]: babble, learn the kinematic-chain schema from
//! the encoders and the camera's sightings, then reach goals with the description and with the
//! learnt schema, open loop and closed through the camera. The world's [`Referee`] judges every
//! figure; nothing it knows reaches the learner or the controller.

use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::body::Body;
use crate::error::{Error, Result};
use crate::kinematics::Chain;
use crate::schema::adapt::{AdaptParams, ChainAdapter, ChangedPart};
use crate::schema::chain::ChainSchema;
use crate::schema::eval::{ErrorStats, predict};
use crate::schema::{Schema, SchemaMap};
use crate::world::{
    Babbled, Image, Referee, Settle, World, babble, follow_watched, move_to, move_to_watched,
};

/// What a run does.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldRunParams {
    /// Postures babbled to learn from.
    pub looks: usize,
    /// Fresh postures the schema and the description are judged on.
    pub check_looks: usize,
    /// Goals reached with each body (description, learnt schema).
    pub goals: usize,
    /// Most corrections of the perception–action loop per goal.
    pub corrections: usize,
    /// The closed loop stops when the camera sees the hand this close to the goal (m).
    pub tolerance_m: f64,
    /// Frames kept (spread over the babbling) for the user to see.
    pub frames_kept: usize,
    /// Seed of the babbling, the check postures and the goals.
    pub seed: u64,
    /// How commanded postures are waited for.
    pub settle: Settle,
    /// Record the encoders and the referee's true body during the reaches (for the 3D page).
    pub record: bool,
}

impl Default for WorldRunParams {
    fn default() -> Self {
        WorldRunParams {
            looks: 200,
            check_looks: 100,
            goals: 20,
            corrections: 5,
            tolerance_m: 5e-4,
            frames_kept: 4,
            seed: 1,
            settle: Settle::default(),
            record: false,
        }
    }
}

/// Which body model drove a reach.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Driver {
    /// The nominal description.
    Description,
    /// The schema learnt in the world.
    Learnt,
}

impl Driver {
    /// The driver's name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Driver::Description => "description",
            Driver::Learnt => "learnt",
        }
    }
}

/// One goal reached in the world.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct WorldReach {
    /// The body model that drove it.
    pub driver: Driver,
    /// The goal (m, the robot's base frame as it believes it).
    pub goal: [f64; 3],
    /// How far the true hand settled from the goal after the planned motion (m).
    pub open_miss_m: f64,
    /// How far it settled after the corrections through the camera (m).
    pub closed_miss_m: f64,
    /// Corrections made.
    pub corrections: usize,
    /// Whether the camera saw the hand at the last look; where it did not, the correction used
    /// the body model at the encoders' reading.
    pub seen: bool,
}

/// What a run gave.
#[derive(Debug, Clone)]
pub struct WorldRun {
    /// The babbling: looks kept and left out, simulated time.
    pub babbled: Babbled,
    /// The schema learnt from it.
    pub schema: Schema,
    /// Whole-range RMSE of the learnt schema against the referee's truth (mm), on fresh looks.
    pub learnt_rmse_mm: f64,
    /// The same for the description (mm).
    pub nominal_rmse_mm: f64,
    /// Fresh looks the errors were taken on.
    pub checked: usize,
    /// Every goal with each driver.
    pub reaches: Vec<WorldReach>,
    /// A few of the frames the babbling looked through.
    pub frames: Vec<Image>,
    /// Simulated time in all (s).
    pub sim_seconds: f64,
    /// Wall time in all (s).
    pub wall_seconds: f64,
    /// Wall time of the babbling alone (s).
    pub babble_wall_seconds: f64,
    /// Camera frames taken.
    pub looks_taken: usize,
    /// What the body did in each reach, where [`WorldRunParams::record`] asked (in `reaches`
    /// order); empty otherwise.
    pub records: Vec<ReachRecord>,
}

/// Least world time between two recorded samples of a reach (s): the page's 20 frames a second.
pub const RECORD_S: f64 = 0.05;

/// What the body did during one reach, for display only (the 3D page): the encoders and the
/// referee's true body, sampled about every [`RECORD_S`] of world time and at the end. Nothing
/// in it reaches the learner or the controller.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReachRecord {
    /// World time since the reach began (s), increasing.
    pub t: Vec<f64>,
    /// The encoders' readings (rad or m), one posture per sample.
    pub q: Vec<f64>,
    /// Where the joints truly were (m), `3·joints` per sample; empty where the referee cannot
    /// say ([`Referee::true_joint_positions`]).
    pub joints: Vec<f64>,
    /// Where the markers truly were (m), `3·markers` per sample.
    pub markers: Vec<f64>,
    start: f64,
}

impl ReachRecord {
    /// Records the world now unless the last sample is less than [`RECORD_S`] ago (`always`:
    /// regardless).
    fn sample<W: World + Referee + ?Sized>(&mut self, world: &mut W, always: bool) -> Result<()> {
        let now = world.time();
        if self.t.is_empty() {
            self.start = now;
        }
        let t = now - self.start;
        if let Some(&last) = self.t.last()
            && (t <= last || (!always && t - last < RECORD_S - 1e-9))
        {
            return Ok(());
        }
        let (n, m) = (world.joints().len(), world.markers().len());
        let (q0, j0, x0) = (self.q.len(), self.joints.len(), self.markers.len());
        self.q.resize(q0 + n, 0.0);
        world.encoders(&mut self.q[q0..])?;
        self.markers.resize(x0 + 3 * m, 0.0);
        world.true_markers(&mut self.markers[x0..])?;
        // Joints are kept only while the referee gives them at every sample.
        if j0 == 3 * n * self.t.len() {
            self.joints.resize(j0 + 3 * n, 0.0);
            if !world.true_joint_positions(&mut self.joints[j0..])? {
                self.joints.clear();
            }
        }
        self.t.push(t);
        Ok(())
    }
}

/// Run the loop in `world` for the description `nominal`; `progress(stage, done, of)` may stop
/// it (returns false).
pub fn run<W: World + Referee + ?Sized>(
    world: &mut W,
    nominal: &Chain,
    params: &WorldRunParams,
    progress: &mut dyn FnMut(&str, usize, usize) -> bool,
) -> Result<WorldRun> {
    if params.looks == 0 || params.looks > 1_000_000 || params.check_looks > 1_000_000 {
        return Err(Error::Invalid(format!(
            "{} looks and {} check looks: give 1 to 1,000,000",
            params.looks, params.check_looks
        )));
    }
    let t0 = Instant::now();
    world.reset()?;
    let sim0 = world.time();
    let babbled = babble(
        world,
        nominal,
        params.looks,
        params.seed,
        None,
        &params.settle,
        &mut |i| progress("babble", i, params.looks),
    )?;
    let mut looks_taken = params.looks;
    let babble_wall_seconds = t0.elapsed().as_secs_f64();
    // A few frames the babbling saw, retaken at postures it kept.
    let mut frames = Vec::new();
    let data = &babbled.observed.data;
    let mut q = vec![0.0; nominal.dof()];
    for k in 0..params.frames_kept.min(data.len()) {
        let i = k * data.len() / params.frames_kept;
        move_to(world, data.joints_of(i), &params.settle, &mut q)?;
        world.look()?;
        looks_taken += 1;
        frames.extend(world.frame());
    }
    if babbled.observed.data.len() < 2 * nominal.dof() {
        return Err(Error::Invalid(format!(
            "{} of {} looks saw every marker: too few to learn {} joints from; move the camera \
             so it sees the markers over the joints' range",
            babbled.observed.data.len(),
            params.looks,
            nominal.dof()
        )));
    }
    let schema = crate::schema::fit::chain_schema_of(&babbled.observed.data, Some(nominal))?;
    let check = babble(
        world,
        nominal,
        params.check_looks,
        params.seed ^ 0x5eed_c4ec,
        None,
        &params.settle,
        &mut |i| progress("check", i, params.check_looks),
    )?;
    looks_taken += params.check_looks;
    let pred = predict(&schema, &check.observed.data.q);
    let learnt_rmse_mm = ErrorStats::from_positions(&pred, &check.observed.truth).rmse_mm;
    let believed = described_positions(nominal, &check.observed.data.q)?;
    let nominal_rmse_mm = ErrorStats::from_positions(&believed, &check.observed.truth).rmse_mm;
    let goals = goals(nominal, params.goals, params.seed)?;
    let points: Vec<&str> = nominal.point_names().collect();
    let described = Body::of_chain(nominal).points(&points).exact().build()?;
    let learnt = Body::of_chain(nominal)
        .points(&points)
        .schema(schema.clone())
        .build()?;
    let mut reaches = Vec::new();
    let mut records = Vec::new();
    for (driver, body) in [(Driver::Description, &described), (Driver::Learnt, &learnt)] {
        world.reset()?;
        for (i, goal) in goals.iter().enumerate() {
            if !progress(driver.name(), i, goals.len()) {
                return Err(Error::Invalid(format!(
                    "stopped after {i} of {} goals",
                    goals.len()
                )));
            }
            let mut record = params.record.then(ReachRecord::default);
            let (r, looks) =
                reach_in_recorded(world, body, driver, *goal, params, record.as_mut())?;
            looks_taken += looks;
            reaches.push(r);
            records.extend(record);
        }
    }
    Ok(WorldRun {
        checked: check.observed.data.len(),
        babbled,
        schema,
        learnt_rmse_mm,
        nominal_rmse_mm,
        reaches,
        frames,
        sim_seconds: world.time() - sim0,
        wall_seconds: t0.elapsed().as_secs_f64(),
        babble_wall_seconds,
        looks_taken,
        records,
    })
}

/// Where the description puts the points for each posture of `q` (row-major), m.
pub fn described_positions(nominal: &Chain, q: &[f64]) -> Result<Vec<f64>> {
    let mut ws = nominal.workspace();
    let mut x = vec![0.0; nominal.n_outputs()];
    let mut out = Vec::with_capacity(q.len() / nominal.dof().max(1) * x.len());
    for qi in q.chunks_exact(nominal.dof()) {
        nominal.positions(&mut ws, qi, &mut x)?;
        out.extend_from_slice(&x);
    }
    Ok(out)
}

/// Goals: where the description puts the main point for postures drawn in the middle 80 % of
/// each joint's range (seeded).
fn goals(nominal: &Chain, n: usize, seed: u64) -> Result<Vec<[f64; 3]>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x60a1);
    let limits = nominal.limits();
    let mut ws = nominal.workspace();
    let mut x = vec![0.0; nominal.n_outputs()];
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let q: Vec<f64> = limits
            .iter()
            .map(|l| l.min + l.span() * (0.1 + 0.8 * rng.random::<f64>()))
            .collect();
        nominal.positions(&mut ws, &q, &mut x)?;
        out.push([x[0], x[1], x[2]]);
    }
    Ok(out)
}

fn distance(a: [f64; 3], b: &[f64]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

/// Reach `goal` in the world with `body`: its motion played through the servos, then up to
/// `corrections` shifts of the virtual target by what is left, as the camera sees the hand (or,
/// where it is hidden, as the body model puts it at the encoders' reading). Returns the outcome
/// and the looks taken.
pub fn reach_in<W: World + Referee + ?Sized>(
    world: &mut W,
    body: &Body,
    driver: Driver,
    goal: [f64; 3],
    params: &WorldRunParams,
) -> Result<(WorldReach, usize)> {
    reach_in_recorded(world, body, driver, goal, params, None)
}

/// [`reach_in`], recording into `record` (where given) what the body did.
pub fn reach_in_recorded<W: World + Referee + ?Sized>(
    world: &mut W,
    body: &Body,
    driver: Driver,
    goal: [f64; 3],
    params: &WorldRunParams,
    mut record: Option<&mut ReachRecord>,
) -> Result<(WorldReach, usize)> {
    let mut watch = |w: &mut W| match record.as_deref_mut() {
        Some(r) => r.sample(w, false),
        None => Ok(()),
    };
    let n = body.dof();
    let limits = body.limits();
    let mut q = vec![0.0; n];
    let mut truth = vec![0.0; 3 * world.markers().len()];
    let mut target = goal;
    let mut looks = 0;
    let mut corrections = 0;
    let mut open_miss_m = f64::NAN;
    let mut seen = false;
    loop {
        world.encoders(&mut q)?;
        for (v, (lo, hi)) in q.iter_mut().zip(&limits) {
            *v = v.clamp(*lo, *hi);
        }
        let (reach, motion) = body.motion_from(target, &q, 50.0)?;
        let samples: Vec<(f64, Vec<f64>)> = (0..motion.len())
            .map(|i| (motion.t_s[i], motion.q_at(i).to_vec()))
            .collect();
        follow_watched(world, &samples, &mut watch)?;
        move_to_watched(world, &reach.q, &params.settle, &mut q, &mut watch)?;
        world.true_markers(&mut truth)?;
        if open_miss_m.is_nan() {
            open_miss_m = distance(goal, &truth[..3]);
        }
        if corrections >= params.corrections {
            break;
        }
        let look = world.look()?;
        looks += 1;
        // Where the hand is: as the camera sees it, else as the body model puts it at the
        // encoders' reading (which the servos' sag is in, but not the model's own error).
        seen = look.markers[0].is_some();
        let hand = match look.markers[0] {
            Some(h) => h,
            None => {
                for (v, (lo, hi)) in q.iter_mut().zip(&limits) {
                    *v = v.clamp(*lo, *hi);
                }
                body.fk(&q)?[0]
            }
        };
        let left = [goal[0] - hand[0], goal[1] - hand[1], goal[2] - hand[2]];
        if left.iter().map(|v| v * v).sum::<f64>().sqrt() <= params.tolerance_m {
            break;
        }
        for k in 0..3 {
            target[k] += left[k];
        }
        corrections += 1;
    }
    if let Some(r) = record {
        r.sample(world, true)?;
    }
    Ok((
        WorldReach {
            driver,
            goal,
            open_miss_m,
            closed_miss_m: distance(goal, &truth[..3]),
            corrections,
            seen,
        },
        looks,
    ))
}

/// A schema's error after a number of observations.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CurvePoint {
    /// Complete looks (every marker seen) the schema was learnt from.
    pub observations: usize,
    /// Whole-range RMSE against the referee's truth on fresh looks (mm).
    pub rmse_mm: f64,
}

/// How the schema's error falls with the observations it is learnt from.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LearningCurve {
    /// One point per count asked for (fewer where the world gave fewer complete looks).
    pub points: Vec<CurvePoint>,
    /// The description's error on the same fresh looks (mm).
    pub nominal_rmse_mm: f64,
    /// Fresh looks the errors were taken on.
    pub checked: usize,
    /// Looks babbled in all, and how many missed a marker.
    pub looks: usize,
    /// Looks that missed a marker.
    pub incomplete: usize,
    /// Simulated time of the babbling (s).
    pub sim_seconds: f64,
    /// Wall time of the babbling (s).
    pub wall_seconds: f64,
}

/// Babble until `counts`' largest number of complete looks is reached (at most four times as
/// many looks), then learn from the first `n` for each `n` of `counts`, each judged on
/// `check_looks` fresh looks.
pub fn learning_curve<W: World + Referee + ?Sized>(
    world: &mut W,
    nominal: &Chain,
    counts: &[usize],
    check_looks: usize,
    seed: u64,
    settle: &Settle,
    progress: &mut dyn FnMut(&str, usize, usize) -> bool,
) -> Result<LearningCurve> {
    let most = counts.iter().copied().max().unwrap_or(0);
    if most == 0 || most > 1_000_000 {
        return Err(Error::Invalid(format!(
            "observation counts {counts:?}: give 1 to 1,000,000"
        )));
    }
    world.reset()?;
    let (sim0, t0) = (world.time(), Instant::now());
    let n = nominal.dof();
    let mut data: Option<crate::babble::Dataset> = None;
    let (mut looks, mut incomplete, mut round) = (0, 0, 0u64);
    while data.as_ref().map_or(0, |d| d.len()) < most && looks < 4 * most {
        let have = data.as_ref().map_or(0, |d| d.len());
        let ask = (most - have).max(16);
        let b = babble(
            world,
            nominal,
            ask,
            seed.wrapping_add(round),
            None,
            settle,
            &mut |i| progress("babble", have + i, most),
        )?;
        looks += b.commanded;
        incomplete += b.incomplete;
        round += 1;
        match &mut data {
            None => data = Some(b.observed.data),
            Some(d) => {
                d.q.extend_from_slice(&b.observed.data.q);
                d.x.extend_from_slice(&b.observed.data.x);
                d.meta.samples += b.observed.data.len();
            }
        }
    }
    let data = data.expect("babbled at least once");
    let (sim_seconds, wall_seconds) = (world.time() - sim0, t0.elapsed().as_secs_f64());
    let check = babble(
        world,
        nominal,
        check_looks,
        seed ^ 0x5eed_c4ec,
        None,
        settle,
        &mut |i| progress("check", i, check_looks),
    )?;
    let believed = described_positions(nominal, &check.observed.data.q)?;
    let nominal_rmse_mm = ErrorStats::from_positions(&believed, &check.observed.truth).rmse_mm;
    let m = data.n_outputs();
    let mut points = Vec::new();
    for &c in counts {
        let k = c.min(data.len());
        if k < 2 * n {
            continue;
        }
        let mut part = data.clone();
        part.q.truncate(k * n);
        part.x.truncate(k * m);
        part.meta.samples = k;
        let schema = crate::schema::fit::chain_schema_of(&part, Some(nominal))?;
        let pred = predict(&schema, &check.observed.data.q);
        points.push(CurvePoint {
            observations: k,
            rmse_mm: ErrorStats::from_positions(&pred, &check.observed.truth).rmse_mm,
        });
    }
    Ok(LearningCurve {
        points,
        nominal_rmse_mm,
        checked: check.observed.data.len(),
        looks,
        incomplete,
        sim_seconds,
        wall_seconds,
    })
}

/// One world's figures: the learning curve, and a run's reaches and speed.
#[derive(Debug, Clone)]
pub struct WorldFigures {
    /// The schema's error against the observations it is learnt from.
    pub curve: LearningCurve,
    /// Babbling, learning and reaching with the description and the learnt schema.
    pub run: WorldRun,
}

/// [`learning_curve`] over `counts`, then [`run`] with `params`, in one world.
pub fn figures<W: World + Referee + ?Sized>(
    world: &mut W,
    nominal: &Chain,
    counts: &[usize],
    params: &WorldRunParams,
    progress: &mut dyn FnMut(&str, usize, usize) -> bool,
) -> Result<WorldFigures> {
    let curve = learning_curve(
        world,
        nominal,
        counts,
        params.check_looks,
        params.seed,
        &params.settle,
        progress,
    )?;
    let run = run(world, nominal, params, progress)?;
    Ok(WorldFigures { curve, run })
}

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
    /// The noise per axis the fit left in the sightings (mm), the measured follower's.
    pub measured_noise_mm: f64,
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
    let learn = babble(
        world,
        nominal,
        p.learn_looks,
        p.seed,
        None,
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
    let schema = crate::schema::fit::chain_schema_of(data, Some(nominal))?;
    let SchemaMap::Chain(chain) = schema.map else {
        unreachable!("a chain fit gives a chain schema")
    };
    // Floored: a noiseless camera would leave the filter nothing to weigh its innovations by.
    let measured_noise_mm =
        (crate::schema::chain_fit::residual_noise(&chain, &data.q, &data.x)? * 1e3).max(0.01);
    let given = ChainAdapter::after_fit(chain.clone(), p.adapt.clone(), &data.q, &data.x)?;
    let measured = ChainAdapter::after_fit(
        chain,
        AdaptParams {
            noise_mm: measured_noise_mm,
            ..p.adapt.clone()
        },
        &data.q,
        &data.x,
    )?;
    let before = babble(
        world,
        nominal,
        p.check_looks,
        p.seed ^ 0x5eed_c4ec,
        None,
        &p.settle,
        &mut |i| progress("check", i, p.check_looks),
    )?;
    let before_mm = followed_error(measured.schema(), &before.observed)?;
    let mut changes = Vec::with_capacity(names.len());
    for (k, name) in names.iter().enumerate() {
        strike(world, k)?;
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
            let follow_all = |start: &ChainAdapter| -> Result<Followed> {
                let mut f = start.clone();
                let mut error_mm = vec![followed_error(f.schema(), &after.observed)?];
                let (mut detected, mut kept) = (0, None);
                for i in 0..d.len() {
                    let step = f.observe(d.joints_of(i), d.positions_of(i))?;
                    detected += usize::from(step.change);
                    kept = step.kept.or(kept);
                    error_mm.push(followed_error(f.schema(), &after.observed)?);
                }
                Ok(Followed {
                    first_under: error_mm.iter().position(|e| *e < p.under_mm),
                    error_mm,
                    detected,
                    kept,
                })
            };
            streams.push(RecoveryStream {
                seed,
                looks: looks.commanded,
                measured: follow_all(&measured)?,
                given: follow_all(&given)?,
            });
        }
        changes.push(ChangeRecovery {
            change: name.to_string(),
            checked: after.observed.data.len(),
            streams,
        });
    }
    Ok(Recovery {
        learnt_from: data.len(),
        before_mm,
        measured_noise_mm,
        given_noise_mm: p.adapt.noise_mm,
        changes,
        sim_seconds: world.time() - sim0,
        wall_seconds: t0.elapsed().as_secs_f64(),
    })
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

/// Where a world's wall time goes: babbled looks split into settling (the physics) and the
/// look (the frame and the detector), and reaches followed with the camera looking at a fixed
/// rate of simulated time during the motion.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct WorldSpeed {
    /// Looks babbled.
    pub looks: usize,
    /// Simulated time settling per look (s).
    pub settle_sim_s: f64,
    /// Wall time settling per look (ms).
    pub settle_wall_ms: f64,
    /// Wall time of one look (ms).
    pub look_wall_ms: f64,
    /// Reaches followed.
    pub reaches: usize,
    /// The camera's rate during them (Hz of simulated time).
    pub camera_hz: f64,
    /// Simulated time of the reaches (s).
    pub follow_sim_s: f64,
    /// Wall time of the reaches (s).
    pub follow_wall_s: f64,
    /// Frames taken during them.
    pub follow_frames: usize,
}

/// Measure [`WorldSpeed`]: `looks` babbled postures (seeded), then `reaches` motions of the
/// description to goals as [`run`] draws them, played through the servos while the camera
/// looks every `1 / camera_hz` s of simulated time.
pub fn speed<W: World + Referee + ?Sized>(
    world: &mut W,
    nominal: &Chain,
    looks: usize,
    reaches: usize,
    camera_hz: f64,
    seed: u64,
    settle: &Settle,
) -> Result<WorldSpeed> {
    if looks == 0 || looks > 1_000_000 || reaches > 1_000_000 {
        return Err(Error::Invalid(format!(
            "speed: {looks} looks and {reaches} reaches: give 1 to 1,000,000 looks"
        )));
    }
    if !(camera_hz.is_finite() && camera_hz > 0.0 && camera_hz <= 1e4) {
        return Err(Error::Invalid(format!(
            "speed: a camera at {camera_hz} Hz: give (0, 10000]"
        )));
    }
    world.reset()?;
    let postures = crate::babble::babble(
        nominal,
        &crate::babble::BabbleParams {
            samples: looks,
            seed,
            ..crate::babble::BabbleParams::default()
        },
    )?;
    let mut q = vec![0.0; nominal.dof()];
    let (mut sim, mut settle_wall, mut look_wall) = (0.0, 0.0, 0.0);
    for target in postures.q.chunks_exact(nominal.dof()) {
        let t = Instant::now();
        sim += move_to(world, target, settle, &mut q)?;
        settle_wall += t.elapsed().as_secs_f64();
        let t = Instant::now();
        world.look()?;
        look_wall += t.elapsed().as_secs_f64();
    }
    let points: Vec<&str> = nominal.point_names().collect();
    let body = Body::of_chain(nominal).points(&points).exact().build()?;
    let limits = body.limits();
    let period = 1.0 / camera_hz;
    let (mut frames, t, sim0) = (0, Instant::now(), world.time());
    for goal in goals(nominal, reaches, seed)? {
        world.encoders(&mut q)?;
        for (v, (lo, hi)) in q.iter_mut().zip(&limits) {
            *v = v.clamp(*lo, *hi);
        }
        let (_, motion) = body.motion_from(goal, &q, 50.0)?;
        // Each sample commanded at its time, a frame at every camera tick between.
        let start = world.time();
        let mut next_frame = start;
        for i in 0..motion.len() {
            let at = start + motion.t_s[i];
            while next_frame < at {
                world.advance(next_frame - world.time())?;
                world.look()?;
                frames += 1;
                next_frame += period;
            }
            world.advance(at - world.time())?;
            world.command(motion.q_at(i))?;
        }
    }
    Ok(WorldSpeed {
        looks,
        settle_sim_s: sim / looks as f64,
        settle_wall_ms: settle_wall / looks as f64 * 1e3,
        look_wall_ms: look_wall / looks as f64 * 1e3,
        reaches,
        camera_hz,
        follow_sim_s: world.time() - sim0,
        follow_wall_s: t.elapsed().as_secs_f64(),
        follow_frames: frames,
    })
}
