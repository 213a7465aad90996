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
use crate::schema::Schema;
use crate::schema::eval::{ErrorStats, predict};
mod looking;
mod recovery;
mod speed;

pub use self::looking::{
    WorldLookPoint, WorldLooking, WorldLookingParams, learn_by_looking_in, look_actively,
    look_through,
};

pub use self::recovery::{
    ChangeRecovery, Followed, Recovery, RecoveryParams, RecoveryStream, recovery,
};
pub use self::speed::{WorldSpeed, speed};
use crate::observe::feasible::LookCheck;
use crate::world::{
    Babbled, Image, Referee, Settle, World, babble, babble_checked, follow_watched, move_to,
    move_to_watched,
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
    /// Choose the looks after the first where they most reduce the schema's predicted variance
    /// ([`look_actively`]) instead of babbling them all.
    pub active: bool,
    /// The description's links' radius active looks keep them clear of one another with (m;
    /// none: not checked).
    pub link_radius: Option<f64>,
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
            active: false,
            link_radius: None,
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
    let (babbled, chosen) = match params.active {
        false => (
            babble_checked(
                world,
                nominal,
                params.looks,
                params.seed,
                &look_check(world, params),
                &params.settle,
                &mut |i| progress("babble", i, params.looks),
            )?,
            None,
        ),
        true => {
            let (b, s) = look_actively(
                world,
                nominal,
                params.looks,
                params.seed,
                params.link_radius,
                &params.settle,
                &mut |i| progress("look", i, params.looks),
            )?;
            (b, Some(s))
        }
    };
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
    let schema = match chosen {
        Some(s) => s,
        None => crate::schema::fit::chain_schema_of_sightings(
            &babbled.observed.data,
            (!babbled.noise.is_empty()).then_some(babbled.noise.as_slice()),
            Some(nominal),
        )?,
    };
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
/// many looks), each posture first taken by `check` when given, then learn from the first `n`
/// for each `n` of `counts`, each judged on `check_looks` fresh looks.
#[allow(clippy::too_many_arguments)]
pub fn learning_curve<W: World + Referee + ?Sized>(
    world: &mut W,
    nominal: &Chain,
    counts: &[usize],
    check_looks: usize,
    seed: u64,
    check: Option<&LookCheck>,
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
    // The sightings' covariances, while every round stated them.
    let mut noise: Option<Vec<f64>> = Some(Vec::new());
    let (mut looks, mut incomplete, mut round) = (0, 0, 0u64);
    while data.as_ref().map_or(0, |d| d.len()) < most && looks < 4 * most {
        let have = data.as_ref().map_or(0, |d| d.len());
        let ask = (most - have).max(16);
        let mut shown = |i| progress("babble", have + i, most);
        let b = match check {
            Some(c) => babble_checked(
                world,
                nominal,
                ask,
                seed.wrapping_add(round),
                c,
                settle,
                &mut shown,
            )?,
            None => babble(
                world,
                nominal,
                ask,
                seed.wrapping_add(round),
                None,
                settle,
                &mut shown,
            )?,
        };
        looks += b.commanded;
        incomplete += b.incomplete;
        round += 1;
        match &mut noise {
            Some(all) if !b.noise.is_empty() || b.observed.data.is_empty() => {
                all.extend_from_slice(&b.noise)
            }
            all => *all = None,
        }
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
        let stated = noise.as_ref().map(|c| &c[..3 * k * m]);
        let schema = crate::schema::fit::chain_schema_of_sightings(&part, stated, Some(nominal))?;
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

/// What babbled looks are kept to: the markers inside `world`'s view where the description puts
/// them, and with `params.link_radius`, its links clear of one another and of the markers'
/// lines of sight.
fn look_check<W: World + ?Sized>(world: &W, params: &WorldRunParams) -> LookCheck {
    LookCheck {
        view: world.view(),
        link_radius: params.link_radius,
    }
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
    let check = look_check(world, params);
    let curve = learning_curve(
        world,
        nominal,
        counts,
        params.check_looks,
        params.seed,
        Some(&check),
        &params.settle,
        progress,
    )?;
    let run = run(world, nominal, params, progress)?;
    Ok(WorldFigures { curve, run })
}
