//! The fuse-box assembly (SPEC §6, the paper's §3.2): a fuse is picked, carried over the
//! obstacles and inserted in a fuse box's hole, every step imagined on the body schema before it
//! runs and judged on the true body and the true objects. Two cells run it, both on the stages
//! of `kinematic` (the computed world, seen through the paper's perception model):
//!
//! - [`icub`]: the iCub, the right hand inserting and the left hand pushing the box;
//! - [`pair`]: two industrial arms, one inserting and one pushing.
//!
//! [`physical`] runs the same assembly on the `World` seam (camera pixels, MuJoCo's contact) on
//! the cells of [`cells`]. This module holds what the kinematic cells share (the parameters, the
//! outcome and the imagined plan, the seen obstacles and the insertion's judgement, random
//! layouts), [`Workcell`], which picks the cell a scene describes, and [`run_trials`], the trial
//! loop.

pub mod cells;
pub mod icub;
mod kinematic;
pub mod pair;
pub mod physical;

pub use icub::{Cell, imagine_plan};

use nalgebra::{Isometry3, Point3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};
use crate::pmp::preset::Knowledge;
use crate::tasks::avoid::AvoidParams;
use crate::tasks::geometry::{P3, Shape};
use crate::tasks::perception::Eye;
use crate::tasks::scene::Scene;

/// How the assembly runs.
#[derive(Debug, Clone, PartialEq)]
pub struct AssemblyParams {
    /// The palm this far above the fuse's centre holds it (mm).
    pub grasp_height_mm: f64,
    /// Pick succeeds with the true palm this close to the grasp point (mm).
    pub grasp_tolerance_mm: f64,
    /// The fuse is aligned this far above the hole before insertion (mm).
    pub approach_mm: f64,
    /// Largest push imagination may choose (mm).
    pub max_push_mm: f64,
    /// Pushes tried before giving up (each one seen and imagined again).
    pub max_pushes: usize,
    /// Insertion: a second alignment just above the hole, to this tolerance (mm), then down.
    pub insert_tolerance_mm: f64,
    /// Radius of the pushing hand's front, where it meets the box (mm).
    pub hand_radius_mm: f64,
    /// Imagined restarts for the reachability checks.
    pub restarts: usize,
}

impl Default for AssemblyParams {
    fn default() -> Self {
        AssemblyParams {
            grasp_height_mm: 40.0,
            grasp_tolerance_mm: 8.0,
            approach_mm: 30.0,
            max_push_mm: 240.0,
            max_pushes: 3,
            insert_tolerance_mm: 4.0,
            hand_radius_mm: 25.0,
            restarts: 10,
        }
    }
}

/// One step of a trial, for the report, the plots and the 3D view.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// What the step did, as the report names it (e.g. "push the box").
    pub name: String,
    /// The true palm path of the arm that moved (mm).
    pub palm_path: Vec<P3>,
    /// The joint motion of the step, to replay it.
    pub motion: StepMotion,
}

/// Most postures a [`StepMotion`] keeps of one relaxation: smooth enough to replay, small
/// enough to keep every trial's.
pub const REPLAY_SAMPLES: usize = 40;

/// The joint motion of one step on the trial's timeline: which body moved, the model joints it
/// drives, and postures along it.
#[derive(Debug, Clone, PartialEq)]
pub struct StepMotion {
    /// The body that moved: 0 the iCub (or the inserting arm), 1 the pushing arm.
    pub robot: usize,
    /// The arm that moved, in words ("right arm + torso", "pusher").
    pub arm: String,
    /// The model joints it drives, in the order of each posture.
    pub joints: Vec<String>,
    /// Sample times on the trial's timeline (s), increasing.
    pub t_s: Vec<f64>,
    /// One posture per sample (rad).
    pub q: Vec<Vec<f64>>,
}

impl StepMotion {
    /// An empty motion of `robot` starting at `start_s`.
    pub(crate) fn new(robot: usize, arm: &str, joints: &[String], start_s: f64) -> StepMotion {
        StepMotion {
            robot,
            arm: arm.to_string(),
            joints: joints.to_vec(),
            t_s: vec![start_s],
            q: Vec::new(),
        }
    }

    /// When the motion ends (s).
    pub fn end_s(&self) -> f64 {
        self.t_s.last().copied().unwrap_or(0.0)
    }

    /// Appends `path` (postures evenly spread over `duration_s`, from the current end),
    /// thinned to at most [`REPLAY_SAMPLES`] (its last always kept). A sample no later than
    /// the motion's end is left out: a segment starting where the last ended does not repeat it.
    pub(crate) fn segment(&mut self, path: &[Vec<f64>], duration_s: f64) -> &mut Self {
        let n = path.len();
        if n == 0 {
            return self;
        }
        let t0 = self.end_s();
        if self.q.is_empty() {
            // Until the first posture, the one time held is the start.
            self.t_s.clear();
        }
        let k = REPLAY_SAMPLES.clamp(2, n.max(2));
        let mut picks: Vec<usize> = (0..k)
            .map(|i| ((i * (n - 1)) as f64 / (k - 1) as f64).round() as usize)
            .collect();
        picks.dedup();
        for i in picks {
            let t = t0 + duration_s * i as f64 / (n - 1).max(1) as f64;
            if !self.q.is_empty() && t <= self.end_s() {
                continue;
            }
            self.t_s.push(t);
            self.q.push(path[i].clone());
        }
        self
    }
}

/// Where the grasp holds the fuse, for drawing it carried.
#[derive(Debug, Clone, PartialEq)]
pub struct Grasp {
    /// When the hand closed on it, on the trial's timeline (s).
    pub at_s: f64,
    /// The hand's frame in the model that holds it ("r_palm", "tcp").
    pub hand: String,
    /// The fuse's centre in that frame (mm).
    pub fuse_in_hand_mm: P3,
}

/// A closest approach of the two arms' links: the distance between their surfaces, when, and
/// the closest points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    /// The distance between the capsules' surfaces (mm; < 0: they overlap).
    pub distance_mm: f64,
    /// When, on the trial's timeline (s).
    pub t_s: f64,
    /// The closest point on the inserter's links (world, mm).
    pub inserter_mm: P3,
    /// The closest point on the pusher's links (world, mm).
    pub pusher_mm: P3,
}

/// The stage of a trial at which it stopped early.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// An imagined motion did not reach, or would bring the arms too close.
    Imagination,
    /// The hand missed the fuse.
    Pick,
    /// No path over the obstacles to the hole.
    Path,
    /// The fuse ended off the hole.
    Insertion,
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Stage::Imagination => "imagination",
            Stage::Pick => "pick",
            Stage::Path => "path",
            Stage::Insertion => "insertion",
        })
    }
}

/// Why a trial stopped early: its stage, which the reports count, and the details in words.
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    /// Where it stopped.
    pub stage: Stage,
    /// What happened, in words (for people; no report reads it).
    pub why: String,
}

impl Failure {
    pub(crate) fn new(stage: Stage, why: impl Into<String>) -> Failure {
        Failure {
            stage,
            why: why.into(),
        }
    }
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.stage, self.why)
    }
}

/// A trial's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct AssemblyOutcome {
    /// The true hand point (palm or TCP) ended within the grasp tolerance of the grasp point.
    pub pick: bool,
    /// The box was pushed.
    pub pushed: bool,
    /// The shift the box got (mm).
    pub push_mm: f64,
    /// The true fuse's axis ended within the hole's clearance of the true hole's centre.
    pub insertion: bool,
    /// True distance of the hand point (the iCub's palm, an arm's TCP) to the grasp point at
    /// the grasp (mm).
    pub grasp_error_mm: f64,
    /// True horizontal distance of the fuse's axis from the hole's centre at the end (mm).
    pub insertion_error_mm: f64,
    /// Perception loops run aligning the fuse over the hole, then again just above it.
    pub align_loops: usize,
    /// Why the trial stopped early, if it did.
    pub failure: Option<Failure>,
    /// A push was made with the torso recruited (the iCub's left arm alone could not make it).
    pub torso_recruited: bool,
    /// The steps run, in order.
    pub steps: Vec<Step>,
    /// The two arms of an industrial cell: their schedule and closest approach.
    pub arms: Option<pair::ArmsOutcome>,
    /// What the eye saw of the hand itself, with the posture of each look (the iCub's
    /// hand–fuse loop): observations for a body schema that follows the body.
    pub hand_sightings: Vec<(Vec<f64>, P3)>,
    /// Postures the inserting arm passed through (ten along each relaxation and its end, every
    /// posture of a perception loop): where the camera can look at its links.
    pub inserter_postures: Vec<Vec<f64>>,
    /// The same for the pusher of a two-arm cell.
    pub pusher_postures: Vec<Vec<f64>>,
    /// How the fuse was held once picked; `None`: it was not picked.
    pub grasp: Option<Grasp>,
    /// Where the true box ended (x, y; mm) when it was pushed.
    pub box_end_mm: Option<[f64; 2]>,
}

impl AssemblyOutcome {
    /// Nothing done yet.
    pub fn empty() -> AssemblyOutcome {
        AssemblyOutcome {
            pick: false,
            pushed: false,
            push_mm: 0.0,
            insertion: false,
            grasp_error_mm: f64::NAN,
            insertion_error_mm: f64::NAN,
            align_loops: 0,
            failure: None,
            torso_recruited: false,
            steps: Vec::new(),
            hand_sightings: Vec::new(),
            inserter_postures: Vec::new(),
            pusher_postures: Vec::new(),
            arms: None,
            grasp: None,
            box_end_mm: None,
        }
    }
}

/// Millimetres of a point in metres.
fn to_mm(p: Point3<f64>) -> P3 {
    [p.x * 1e3, p.y * 1e3, p.z * 1e3]
}

/// A random layout of `scene` (fuse and box positions drawn from its ranges), seeded.
pub fn random_layout(scene: &Scene, seed: u64) -> Result<Scene> {
    let l = scene.layouts.as_ref().ok_or_else(|| {
        Error::Invalid(format!(
            "scene '{}' has no [layouts] ranges to draw random layouts from",
            scene.name
        ))
    })?;
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let u = |r: &mut ChaCha8Rng, a: [f64; 2]| {
        if a[1] > a[0] {
            r.random_range(a[0]..a[1])
        } else {
            a[0]
        }
    };
    let mut s = scene.clone();
    for _ in 0..10_000 {
        s.fuse.position_mm = [u(&mut r, l.fuse_x_mm), u(&mut r, l.fuse_y_mm)];
        s.fuse_box.position_mm = [u(&mut r, l.box_x_mm), u(&mut r, l.box_y_mm)];
        let d = ((s.fuse.position_mm[0] - s.fuse_box.position_mm[0]).powi(2)
            + (s.fuse.position_mm[1] - s.fuse_box.position_mm[1]).powi(2))
        .sqrt();
        if d >= l.min_separation_mm {
            return Ok(s);
        }
    }
    Err(Error::Invalid(format!(
        "scene '{}': no layout keeps the fuse {} mm from the box",
        scene.name, l.min_separation_mm
    )))
}

/// The obstacles and the fuse box as seen (each shifted by where its centre, or the box's hole,
/// is seen), raised by `hang_mm`: what the point holding a fuse that hangs that far below it
/// must carry it over.
pub(crate) fn seen_obstacles(
    scene: &Scene,
    eye: &mut Eye,
    seen_hole: P3,
    hang_mm: f64,
) -> Vec<Shape> {
    let mut obstacles: Vec<Shape> = Vec::new();
    for o in &scene.obstacle {
        let c = o.center();
        let seen = eye.see(c);
        obstacles.push(shift_shape(
            o,
            [seen[0] - c[0], seen[1] - c[1], seen[2] - c[2]],
        ));
    }
    let h = scene.hole();
    obstacles.push(shift_shape(
        &scene.box_shape(),
        [
            seen_hole[0] - h[0],
            seen_hole[1] - h[1],
            seen_hole[2] - h[2],
        ],
    ));
    obstacles
        .iter()
        .map(|o| shift_shape(o, [0.0, 0.0, hang_mm]))
        .collect()
}

/// The carry's path parameters: the carried fuse, as a sphere of its half height, keeps a 10 mm
/// margin.
pub(crate) fn carry_params(scene: &Scene) -> AvoidParams {
    AvoidParams {
        hand_radius_mm: 0.5 * scene.fuse.height_mm,
        margin_mm: 10.0,
        ..Default::default()
    }
}

/// Judges the insertion: the true fuse (held at `grasp_mm` in the hand frame `pose`) within the
/// hole's clearance of the true hole's centre.
pub(crate) fn judge_insertion(
    out: &mut AssemblyOutcome,
    scene: &Scene,
    pose: &Isometry3<f64>,
    grasp_mm: P3,
) {
    let fuse_now =
        to_mm(pose * Point3::new(grasp_mm[0] * 1e-3, grasp_mm[1] * 1e-3, grasp_mm[2] * 1e-3));
    let hole = scene.hole();
    out.insertion_error_mm =
        ((fuse_now[0] - hole[0]).powi(2) + (fuse_now[1] - hole[1]).powi(2)).sqrt();
    let clearance = 0.5 * (scene.fuse_box.hole_diameter_mm - scene.fuse.diameter_mm);
    out.insertion = out.insertion_error_mm <= clearance;
    if !out.insertion {
        out.failure = Some(Failure::new(
            Stage::Insertion,
            format!(
                "the fuse is {:.1} mm off the hole's centre (clearance {clearance:.1} mm)",
                out.insertion_error_mm
            ),
        ));
    }
}

/// The shape moved by `d` (mm).
pub(crate) fn shift_shape(s: &Shape, d: P3) -> Shape {
    let m = |p: P3| [p[0] + d[0], p[1] + d[1], p[2] + d[2]];
    match s.clone() {
        Shape::Box { center_mm, size_mm } => Shape::Box {
            center_mm: m(center_mm),
            size_mm,
        },
        Shape::Sphere {
            center_mm,
            radius_mm,
        } => Shape::Sphere {
            center_mm: m(center_mm),
            radius_mm,
        },
        Shape::Cylinder {
            base_mm,
            radius_mm,
            height_mm,
        } => Shape::Cylinder {
            base_mm: m(base_mm),
            radius_mm,
            height_mm,
        },
    }
}

/// The plan imagination makes before anything moves: every decision of [`run`] taken on the
/// body schema from one look at the scene, with no motion and no truth.
#[derive(Debug, Clone, PartialEq)]
pub struct ImaginedPlan {
    /// The right hand reaches above the seen fuse.
    pub pick_reachable: bool,
    /// The push the box needs (mm): 0 when the hole is already in reach; `None` when no push up
    /// to the largest allowed brings it there.
    pub push_mm: Option<f64>,
    /// The left hand reaches the far side of the box for that push.
    pub push_reachable: bool,
    /// Height of the bump over the box (mm; 0 straight); `None` when no path clears it.
    pub bump_mm: Option<f64>,
    /// Every step is feasible: imagination predicts success.
    pub feasible: bool,
}

impl ImaginedPlan {
    /// A plan with only the pick decided.
    pub(crate) fn new(pick_reachable: bool) -> ImaginedPlan {
        ImaginedPlan {
            pick_reachable,
            push_mm: None,
            push_reachable: false,
            bump_mm: None,
            feasible: false,
        }
    }

    /// The plan with its verdict: every step feasible.
    pub(crate) fn decided(mut self) -> ImaginedPlan {
        self.feasible = self.pick_reachable && self.push_reachable && self.bump_mm.is_some();
        self
    }
}

/// The cell a scene describes, ready to run: the iCub (right hand inserts, left pushes) or two
/// industrial arms (one inserts, one pushes).
pub enum Workcell {
    /// The iCub: the right hand inserts, the left pushes.
    Icub(Box<Cell>),
    /// Two industrial arms: one inserts, one pushes.
    Pair(Box<pair::PairCell>),
}

impl Workcell {
    /// The cell of `scene` with `schema` (default: the shipped chain schema of its robot: the
    /// iCub's right arm + torso, or the TX90L links).
    pub fn for_scene(scene: &Scene, schema: Option<&crate::schema::Schema>) -> Result<Workcell> {
        scene.validate()?;
        let model = crate::kinematics::builtin::load(&scene.robot)?;
        let shipped_name = crate::schema::shipped::default_for(&scene.robot).ok_or_else(|| {
            Error::Invalid(format!(
                "scene '{}': robot '{}' has no shipped schema; give one",
                scene.name, scene.robot
            ))
        })?;
        let own;
        let schema = match schema {
            Some(s) => s,
            None => {
                own = crate::schema::shipped::load(shipped_name)?;
                &own
            }
        };
        if schema.meta.robot != scene.robot {
            return Err(Error::Invalid(format!(
                "scene '{}' is for robot '{}' but the schema was learnt on '{}'",
                scene.name, scene.robot, schema.meta.robot
            )));
        }
        Ok(match scene.pusher {
            None => Workcell::Icub(Box::new(Cell::icub(
                &model,
                &Knowledge::Schema(Box::new(schema.clone())),
            )?)),
            Some(_) => Workcell::Pair(Box::new(pair::PairCell::staubli(&model, schema, scene)?)),
        })
    }

    /// The assembly's defaults for this cell.
    pub fn params(&self) -> AssemblyParams {
        match self {
            Workcell::Icub(_) => AssemblyParams::default(),
            Workcell::Pair(_) => pair::params(),
        }
    }

    /// Runs the assembly once on `scene` in this cell, with perception seeded by `seed`.
    pub fn run(&self, scene: &Scene, seed: u64, p: &AssemblyParams) -> Result<AssemblyOutcome> {
        match self {
            Workcell::Icub(c) => run(c.as_ref(), scene, seed, p),
            Workcell::Pair(c) => run(c.as_ref(), scene, seed, p),
        }
    }

    /// The plan imagination makes for `scene` in this cell before anything moves, from one
    /// look seeded by `seed`.
    pub fn imagine_plan(
        &self,
        scene: &Scene,
        seed: u64,
        p: &AssemblyParams,
    ) -> Result<ImaginedPlan> {
        match self {
            Workcell::Icub(c) => imagine_plan(c, scene, seed, p),
            Workcell::Pair(c) => pair::imagine_plan(c, scene, seed, p),
        }
    }
}

/// A cell the kinematic stages run in, by reference.
pub enum CellRef<'c> {
    /// The iCub's: the right hand inserts, the left pushes.
    Icub(&'c Cell),
    /// Two industrial arms': one inserts, one pushes.
    Pair(&'c pair::PairCell),
}

/// A cell the kinematic stages run in: the iCub's ([`Cell`]) or the two-arm one
/// ([`pair::PairCell`]). The stages are the same; a cell gives its arms and how they run.
pub trait AssemblyCell {
    /// The cell.
    fn cell(&self) -> CellRef<'_>;

    /// [`run`] seen by a given eye of noise `noise` mm per axis (a camera kept across trials).
    fn run_seen(
        &self,
        scene: &Scene,
        eye: &mut Eye,
        noise: f64,
        p: &AssemblyParams,
    ) -> Result<AssemblyOutcome> {
        match self.cell() {
            CellRef::Icub(c) => {
                let (ins, mut second, plan) = icub::arms(c);
                kinematic::run(&ins, &mut second, plan, scene, eye, noise, p)
            }
            CellRef::Pair(c) => {
                let (ins, mut second, plan) = pair::arms(c);
                kinematic::run(&ins, &mut second, plan, scene, eye, noise, p)
            }
        }
    }
}

/// Runs the assembly once on `scene` in `cell`, with perception seeded by `seed`.
pub fn run(
    cell: &impl AssemblyCell,
    scene: &Scene,
    seed: u64,
    p: &AssemblyParams,
) -> Result<AssemblyOutcome> {
    let mut eye = kinematic::seeded_eye(scene, seed)?;
    cell.run_seen(scene, &mut eye, scene.perception.noise_mm, p)
}

/// One trial of [`run_trials`]: its scene (a random layout of the scene's ranges, or the scene
/// as written), what happened, and what imagination predicted beforehand.
pub struct Trial {
    /// The trial's number, from 0.
    pub index: usize,
    /// The scene it ran: a random layout, or the scene as written.
    pub scene: Scene,
    /// What happened, judged on the true body and the true objects.
    pub outcome: AssemblyOutcome,
    /// What imagination predicted beforehand.
    pub plan: ImaginedPlan,
}

/// Runs `trials` trials on all cores, in batches, and hands each to `each` in trial order as
/// its batch ends: the results stream out, and memory holds one batch whatever the count.
/// With more than one trial and layout ranges in the scene, trial `i` has its own random
/// layout (seeded from `seed` and `i`, so a run is the same however it is batched). `done` is
/// called as each trial ends (a progress bar).
pub fn run_trials(
    scene: &Scene,
    cell: &Workcell,
    params: &AssemblyParams,
    trials: usize,
    seed: u64,
    each: &mut dyn FnMut(Trial) -> Result<()>,
    done: &(dyn Fn() + Sync),
) -> Result<()> {
    use rayon::prelude::*;
    let random = trials > 1 && scene.layouts.is_some();
    let batch = 8 * rayon::current_num_threads();
    for start in (0..trials).step_by(batch) {
        let end = (start + batch).min(trials);
        let results: Vec<Result<Trial>> = (start..end)
            .into_par_iter()
            .map(|i| {
                let s = if random {
                    random_layout(scene, seed * 10_007 + i as u64)?
                } else {
                    scene.clone()
                };
                let outcome = cell.run(&s, seed * 7 + i as u64, params)?;
                let plan = cell.imagine_plan(&s, seed * 7 + i as u64, params)?;
                done();
                Ok(Trial {
                    index: i,
                    scene: s,
                    outcome,
                    plan,
                })
            })
            .collect();
        for t in results {
            each(t?)?;
        }
    }
    Ok(())
}
