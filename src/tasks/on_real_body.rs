//! Acting with a body that is not its description (SPEC §10): the same tasks on a real body
//! (a description plus deviations, [`RealBody`]) seen by a real camera, driven three ways: by the
//! description, by a schema learnt from what the camera saw, and by that schema followed online
//! through the run ([`ChainAdapter`] fed with every look at the hand). A change can strike
//! mid-run (a tool grasped, a link bent, an encoder slipped).
//!
//! Errors are judged against the true body as a perfect camera at the real camera's pose sees
//! it: the schema's frame, and the frame the seen targets are given in.

use std::sync::Arc;

use nalgebra::Isometry3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::align::{AlignParams, AlignRig};
use super::assembly::{self, AssemblyCell, AssemblyOutcome, AssemblyParams, Cell};
use super::geometry::P3;
use super::perception::Eye;
use super::scene::Scene;
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model};
use crate::observe::camera::{Camera, Sighting};
use crate::observe::real_body::RealBody;
use crate::pmp::batch::{BatchParams, Goal, reach_all};
use crate::pmp::preset::{self, Arms, ArmsAdmittance, Knowledge};
use crate::pmp::{Fields, JointField, PmpNetwork, RelaxParams, Relaxation, Stiffness, Verdict};
use crate::schema::adapt::ChainAdapter;
use crate::schema::{Schema, SchemaMap};

/// How the robot knows its body during a run.
#[derive(Debug, Clone)]
pub enum Knower {
    /// The description: what the robot was built to be.
    Nominal,
    /// A schema learnt from the camera before the run, kept as it is.
    Learnt(Box<Schema>),
    /// That schema, followed online: every look at the hand updates it.
    Adapted {
        /// The schema learnt before the run.
        schema: Box<Schema>,
        /// The filter that updates the schema from each look.
        adapter: Box<ChainAdapter>,
        /// Looks the filter took in.
        accepted: usize,
        /// Looks the filter turned down.
        rejected: usize,
    },
}

impl Knower {
    /// A learnt chain schema followed online from `adapter` (its state after the fit).
    pub fn adapted(schema: Schema, adapter: ChainAdapter) -> Result<Knower> {
        if !matches!(schema.map, SchemaMap::Chain(_)) {
            return Err(Error::Invalid(format!(
                "following the body online needs a kinematic-chain schema, not {}",
                schema.summary()
            )));
        }
        Ok(Knower::Adapted {
            schema: Box::new(schema),
            adapter: Box::new(adapter),
            accepted: 0,
            rejected: 0,
        })
    }

    /// Its label in reports: `description`, `learnt` or `learnt, followed online`.
    pub fn name(&self) -> &'static str {
        match self {
            Knower::Nominal => "description",
            Knower::Learnt(_) => "learnt",
            Knower::Adapted { .. } => "learnt, followed online",
        }
    }

    /// What drives the body now.
    pub fn knowledge(&self) -> Knowledge {
        match self {
            Knower::Nominal => Knowledge::Exact,
            Knower::Learnt(s) => Knowledge::Schema(s.clone()),
            Knower::Adapted {
                schema, adapter, ..
            } => Knowledge::Schema(Box::new(Schema {
                map: SchemaMap::Chain(adapter.schema().clone()),
                meta: schema.meta.clone(),
            })),
        }
    }

    /// One look at the hand (m, the camera's frame) at posture `q`; only a followed schema
    /// learns from it.
    pub fn observe(&mut self, q: &[f64], seen_m: &[f64]) -> Result<()> {
        if let Knower::Adapted {
            adapter,
            accepted,
            rejected,
            ..
        } = self
        {
            if adapter.observe(q, seen_m)?.accepted {
                *accepted += 1;
            } else {
                *rejected += 1;
            }
        }
        Ok(())
    }
}

/// A kinematic-chain schema learnt from `frames` of `camera`'s observations of `body` (joint
/// readings uniform in `ranges`, the body's limits when `None`), and the filter that follows it
/// from there (its prior the fit's posterior).
pub fn learn_seen(
    body: &RealBody,
    camera: &Camera,
    frames: usize,
    seed: u64,
    ranges: Option<Vec<crate::kinematics::Limits>>,
) -> Result<(Schema, ChainAdapter)> {
    let seen = crate::observe::babble_seen(body, camera, frames, seed, ranges)?;
    let schema = crate::schema::fit::chain_schema_of(&seen.data, Some(&body.nominal))?;
    let SchemaMap::Chain(c) = schema.map.clone() else {
        unreachable!("a chain fit gives a chain schema")
    };
    let adapter = ChainAdapter::after_fit(
        c,
        crate::schema::adapt::AdaptParams::default(),
        &seen.data.q,
        &seen.data.x,
    )?;
    Ok((schema, adapter))
}

/// A change of the real body.
#[derive(Debug, Clone, PartialEq)]
pub enum Change {
    /// A rigid tool grasped: the hand's point moves by this in the hand's frame (mm).
    Grasp([f64; 3]),
    /// The link before chain joint `joint` bent by `deg` about `axis`.
    Bend {
        /// The chain joint whose leading link bends (0-based).
        joint: usize,
        /// The axis of the bend, in the frame the link hangs from.
        axis: [f64; 3],
        /// The bend's angle (deg).
        deg: f64,
    },
    /// Chain joint `joint`'s encoder slipped by `deg`.
    Slip {
        /// The chain joint (0-based).
        joint: usize,
        /// How far the joint sits from what its encoder reads (deg).
        deg: f64,
    },
}

impl Change {
    /// Applies the change to `body`.
    pub fn apply(&self, body: &mut RealBody) -> Result<()> {
        match *self {
            Change::Grasp(o) => body.grasp(o),
            Change::Bend { joint, axis, deg } => body.bend(joint, axis, deg),
            Change::Slip { joint, deg } => body.slip(joint, deg),
        }
    }
}

/// A change that strikes before trial `at`.
#[derive(Debug, Clone, PartialEq)]
pub struct MidRun {
    /// The trial the change strikes before (0-based).
    pub at: usize,
    /// The change.
    pub change: Change,
}

impl std::str::FromStr for MidRun {
    type Err = Error;

    /// `grasp:X,Y,Z@N` (mm in the hand's frame), `bend:JOINT:AX,AY,AZ:DEG@N` or
    /// `slip:JOINT:DEG@N`: the change strikes before trial N (0-based chain joints).
    fn from_str(s: &str) -> Result<MidRun> {
        let bad = |why: &str| {
            Error::Invalid(format!(
                "change '{s}': {why} (give grasp:X,Y,Z@N, bend:JOINT:AX,AY,AZ:DEG@N or \
                 slip:JOINT:DEG@N)"
            ))
        };
        let (what, at) = s.rsplit_once('@').ok_or_else(|| bad("no @N"))?;
        let at: usize = at
            .trim()
            .parse()
            .map_err(|_| bad(&format!("trial '{at}' is not a whole number")))?;
        let num = |v: &str| -> Result<f64> {
            match v.trim().parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(x),
                _ => Err(bad(&format!("'{v}' is not a finite number"))),
            }
        };
        let three = |v: &str| -> Result<[f64; 3]> {
            let p: Vec<f64> = v.split(',').map(num).collect::<Result<_>>()?;
            p.try_into()
                .map_err(|p: Vec<f64>| bad(&format!("{} values where 3 are needed", p.len())))
        };
        let joint = |v: &str| -> Result<usize> {
            v.trim()
                .parse()
                .map_err(|_| bad(&format!("joint '{v}' is not a whole number")))
        };
        let parts: Vec<&str> = what.split(':').collect();
        let change = match parts.as_slice() {
            ["grasp", o] => Change::Grasp(three(o)?),
            ["bend", j, axis, deg] => {
                let axis = three(axis)?;
                if axis.iter().all(|v| *v == 0.0) {
                    return Err(bad("the bend's axis is zero"));
                }
                Change::Bend {
                    joint: joint(j)?,
                    axis,
                    deg: num(deg)?,
                }
            }
            ["slip", j, deg] => Change::Slip {
                joint: joint(j)?,
                deg: num(deg)?,
            },
            _ => return Err(bad("unknown form")),
        };
        Ok(MidRun { at, change })
    }
}

/// The real body through a run: the change strikes before its trial, and the true model
/// follows it.
struct Run {
    body: RealBody,
    truth: Arc<Model>,
    /// The camera's noise per axis, averaged (mm): what the task loops are told.
    noise_mm: f64,
}

impl Run {
    fn new(body: &RealBody, camera: &Camera) -> Result<Run> {
        Ok(Run {
            truth: body.true_model()?,
            body: body.clone(),
            noise_mm: camera.noise.iter().sum::<f64>() / 3.0 * 1e3,
        })
    }
    /// Before trial `i`.
    fn before(&mut self, i: usize, change: Option<&MidRun>) -> Result<()> {
        if let Some(c) = change.filter(|c| c.at == i) {
            c.change.apply(&mut self.body)?;
            self.truth = self.body.true_model()?;
        }
        Ok(())
    }
}

/// Trial `i`'s layout of `scene` (the scene itself when it has no layout ranges).
fn layout(scene: &Scene, seed: u64, i: usize) -> Result<Scene> {
    if scene.layouts.is_some() {
        assembly::random_layout(scene, seed * 10_007 + i as u64)
    } else {
        Ok(scene.clone())
    }
}

fn to_mm(p: &[f64]) -> P3 {
    [p[0] * 1e3, p[1] * 1e3, p[2] * 1e3]
}

/// The real body's point as the real camera sees it in one frame (m), if it is seen.
fn sighting(camera: &Camera, rng: &mut ChaCha8Rng, x_m: &[f64]) -> Option<[f64; 3]> {
    match camera.sight(rng, x_m) {
        Sighting::Seen(p) | Sighting::Outlier(p) => Some(p),
        Sighting::Dropped => None,
    }
}

/// Reaching camera-seen targets one after the other (a Table 3-style set on the real body):
/// each target is the hand's point at a random true posture as a perfect camera sees it; the
/// body model relaxes to it (10 imagined restarts), the real camera then sees where the hand
/// truly is, and a followed schema learns from that look. Returns the error of each reach (mm):
/// the true hand, as seen by a perfect camera, from the target.
pub fn reach_run(
    body: &RealBody,
    camera: &Camera,
    knower: &mut Knower,
    targets: usize,
    change: Option<&MidRun>,
    seed: u64,
) -> Result<Vec<f64>> {
    const BATCH: usize = 10;
    let mut body = body.clone();
    let perfect = camera.clean();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut eye_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let limits = body.nominal.limits();
    let mut ws = body.workspace();
    let mut x = vec![0.0; 3 * body.truth.n_points()];
    let mut errors = Vec::with_capacity(targets);
    let mut done = 0;
    while done < targets {
        let n = BATCH.min(targets - done);
        let mut goals = Vec::with_capacity(n);
        for i in done..done + n {
            if change.is_some_and(|c| c.at == i) {
                change.expect("checked").change.apply(&mut body)?;
                ws = body.workspace();
            }
            let q: Vec<f64> = limits
                .iter()
                .map(|l| rng.random_range(l.min..=l.max))
                .collect();
            body.positions(&mut ws, &q, &mut x)?;
            goals.push(Goal {
                targets: vec![to_mm(&perfect.ideal(&x[..3]))],
            });
        }
        let net = preset::single_chain(&body.nominal, &knower.knowledge(), 1.0)?;
        let (q0, params) = seen_reach(&body, &net);
        for (g, r) in goals.iter().zip(reach_all(&net, &goals, &q0, &params)?) {
            body.positions(&mut ws, &r.q, &mut x)?;
            let p = to_mm(&perfect.ideal(&x[..3]));
            errors.push(super::geometry::dist(p, g.targets[0]));
            if let Some(seen) = sighting(camera, &mut eye_rng, &x[..3]) {
                knower.observe(&r.q, &seen)?;
            }
        }
        done += n;
    }
    Ok(errors)
}

/// One trial of the perception–action–proprioception loop on the real iCub.
#[derive(Debug, Clone, PartialEq)]
pub struct AlignTrial {
    /// True distance of the fuse from where it should be at the end (mm).
    pub error_mm: f64,
    /// Loops the trial ran.
    pub loops: usize,
    /// Whether the loop stopped on its criterion, not on its loop limit.
    pub converged: bool,
}

/// The iCub's right arm + torso driven by `knowledge`, with the exact hand of `truth`.
fn icub_right(
    nominal: &Arc<Model>,
    truth: &Arc<Model>,
    knowledge: &Knowledge,
) -> Result<(PmpNetwork, Chain)> {
    let body = preset::two_arms(
        nominal,
        Arms::Right,
        knowledge,
        ArmsAdmittance::default(),
        true,
        &[],
    )?;
    let hand = Chain::named(truth.clone(), "right_arm_torso")?.with_points(&["r_palm"])?;
    Ok((body, hand))
}

/// The alignment loop (Fig. 8) on the real iCub, `trials` times one after the other: a fuse held
/// 40 mm below the true palm is brought over a hole on the table (z = `table_z_mm`), seen by the
/// real camera (its pose error, its noise); after each trial a followed schema learns from the
/// camera's look at the hand at every loop. The hole is drawn where the TRUE body can bring the
/// fuse.
pub fn align_run(
    body: &RealBody,
    camera: &Camera,
    knower: &mut Knower,
    trials: usize,
    change: Option<&MidRun>,
    table_z_mm: f64,
    seed: u64,
) -> Result<Vec<AlignTrial>> {
    if !body.nominal.model().name.starts_with("icub") || body.nominal.name() != "right_arm_torso" {
        return Err(Error::Invalid(format!(
            "the alignment runs on the iCub's right_arm_torso, not {} / {}",
            body.nominal.model().name,
            body.nominal.name()
        )));
    }
    let nominal = body.nominal.model().clone();
    let mut run = Run::new(body, camera)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(trials);
    for i in 0..trials {
        run.before(i, change)?;
        let truth = &run.truth;
        let (net, hand) = icub_right(&nominal, truth, &knower.knowledge())?;
        let (true_net, _) = icub_right(truth, truth, &Knowledge::Exact)?;
        let q0 = preset::icub_start(&net);
        let grasp = AlignRig::grasp_below(&hand, &net, &q0, 40.0)?;
        let hole = reachable_hole(&true_net, &q0, 40.0, table_z_mm, &mut rng)?;
        let rig = AlignRig {
            body: &net,
            hand: &hand,
            grasp_mm: grasp,
            upright: None,
        };
        let mut eye = Eye::of_camera(camera, rng.random())?;
        let a = rig.align(&q0, hole, &mut eye, run.noise_mm, &AlignParams::default())?;
        let mut hws = hand.workspace();
        let mut pose = [Isometry3::identity()];
        for q in a.postures.iter().take(a.loops.len()) {
            hand.poses(&mut hws, q, &mut pose)?;
            let t = pose[0].translation.vector;
            if let Some(seen) = sighting(camera, &mut rng, &[t.x, t.y, t.z]) {
                knower.observe(q, &seen)?;
            }
        }
        out.push(AlignTrial {
            error_mm: a.true_error_mm,
            loops: a.loops.len(),
            converged: a.converged,
        });
    }
    Ok(out)
}

/// A hole on a 25 mm box on the table in the right arm's part of the workspace, drawn until the
/// true body (`truth`, the exact right arm + torso) brings the palm over it from `q0`, holding
/// the fuse `below_mm` under the palm 30 mm above the hole.
fn reachable_hole(
    truth: &PmpNetwork,
    q0: &[f64],
    below_mm: f64,
    table_z_mm: f64,
    rng: &mut ChaCha8Rng,
) -> Result<P3> {
    let mut relax = Relaxation::new(truth);
    for _ in 0..1000 {
        let hole = [
            rng.random_range(-400.0..-220.0),
            rng.random_range(0.0..130.0),
            table_z_mm + 25.0,
        ];
        let palm = [hole[0], hole[1], hole[2] + 30.0 + below_mm];
        let fields = Fields::one_attractor(truth, "r_palm", palm)?;
        if relax
            .relax(&fields, q0, &RelaxParams::default(), None)?
            .verdict
            == Verdict::Reached
        {
            return Ok(hole);
        }
    }
    Err(Error::Invalid(
        "no hole the true body reaches in 1,000 draws".into(),
    ))
}

/// Assembly trials on a real body: `trials` random layouts of `scene` one after the other, seen
/// by the real camera, `change` striking before its trial, layouts and looks seeded by `seed`.
pub struct AssemblyTrials<'a> {
    /// The real body (for the two-arm cell, both arms).
    pub body: &'a RealBody,
    /// The real camera (for the two-arm cell, in the inserter's frame).
    pub camera: &'a Camera,
    /// The scene the layouts are drawn from.
    pub scene: &'a Scene,
    /// How many trials.
    pub trials: usize,
    /// A change of the body mid-run, if any.
    pub change: Option<&'a MidRun>,
    /// Seeds the layouts and the looks.
    pub seed: u64,
}

impl AssemblyTrials<'_> {
    /// Runs `trial` (the real body as it is before trial `i`, and `i`) for every trial in turn:
    /// what each did.
    fn each(
        &self,
        mut trial: impl FnMut(&Run, usize) -> Result<AssemblyOutcome>,
    ) -> Result<Vec<AssemblyOutcome>> {
        let mut run = Run::new(self.body, self.camera)?;
        let mut out = Vec::with_capacity(self.trials);
        for i in 0..self.trials {
            run.before(i, self.change)?;
            out.push(trial(&run, i)?);
        }
        Ok(out)
    }

    /// Trial `i` in `cell` (built on `run`'s true body) on its layout of the scene.
    fn run_in(
        &self,
        run: &Run,
        cell: &impl AssemblyCell,
        i: usize,
        params: &AssemblyParams,
    ) -> Result<AssemblyOutcome> {
        let mut eye = Eye::of_camera(self.camera, self.seed * 7 + i as u64)?;
        let scene = layout(self.scene, self.seed, i)?;
        cell.run_seen(&scene, &mut eye, run.noise_mm, params)
    }
}

/// The fuse-box assembly (the iCub cell) on the real body, as `t` says; after each trial a
/// followed schema learns from the camera's looks at the hand in the hand–fuse loop.
pub fn icub_assembly_run(
    t: &AssemblyTrials<'_>,
    knower: &mut Knower,
) -> Result<Vec<AssemblyOutcome>> {
    let nominal = t.body.nominal.model().clone();
    let params = AssemblyParams::default();
    t.each(|run, i| {
        let cell = Cell::icub_real(&nominal, &run.truth, &knower.knowledge())?;
        let o = t.run_in(run, &cell, i, &params)?;
        for (q, seen) in &o.hand_sightings {
            knower.observe(q, &seen.map(|v| v * 1e-3))?;
        }
        Ok(o)
    })
}

/// The fuse-box assembly in the two-arm Staubli cell on real arms, as `t` says (both arms as
/// its body says, the points elbow, wrist and tcp; the camera in the inserter's frame); both
/// arms work in `ranges`. `knower` drives the inserter, `pusher` the pusher (a schema learnt in
/// the pusher's base frame, see [`camera_of_pusher`]; the description when `knower` is). After
/// each trial a followed links schema learns from the camera's looks at its arm's links along
/// every motion the arm ran (the pusher's seen in its own base frame).
pub fn pair_assembly_run(
    t: &AssemblyTrials<'_>,
    knower: &mut Knower,
    pusher: &mut Knower,
    ranges: &[crate::kinematics::Limits],
) -> Result<Vec<AssemblyOutcome>> {
    use super::assembly::pair::{self as arm_pair, PairCell};
    let nominal = t.body.nominal.model().clone();
    let params = arm_pair::params();
    let mut rng = ChaCha8Rng::seed_from_u64(t.seed ^ 0x9a1e);
    let pusher_camera = camera_of_pusher(t.camera, t.scene)?;
    t.each(|run, i| {
        let cell = PairCell::staubli_real(
            &nominal,
            &run.truth,
            &knower.knowledge(),
            Some(&pusher.knowledge()),
            Some(ranges.to_vec()),
            t.scene,
        )?;
        let o = t.run_in(run, &cell, i, &params)?;
        let looks = o.inserter_postures.iter();
        look_at_links(&cell.inserter.twin.truth, looks, t.camera, &mut rng, knower)?;
        let looks = o.pusher_postures.iter();
        look_at_links(
            &cell.pusher.twin.truth,
            looks,
            &pusher_camera,
            &mut rng,
            pusher,
        )?;
        Ok(o)
    })
}

/// The camera's looks at every point of `links` (its true body) at each of `postures`, fed to
/// `knower`; a frame where one point is not seen is left out.
fn look_at_links<'a>(
    links: &PmpNetwork,
    postures: impl Iterator<Item = &'a Vec<f64>>,
    camera: &Camera,
    rng: &mut ChaCha8Rng,
    knower: &mut Knower,
) -> Result<()> {
    if !matches!(knower, Knower::Adapted { .. }) {
        return Ok(());
    }
    let mut ws = links.workspace();
    let mut seen = Vec::with_capacity(3 * links.points.len());
    for q in postures {
        links.positions(&mut ws, q)?;
        seen.clear();
        for p in ws.x.chunks_exact(3) {
            match sighting(camera, rng, &[p[0] * 1e-3, p[1] * 1e-3, p[2] * 1e-3]) {
                Some(s) => seen.extend_from_slice(&s),
                None => break,
            }
        }
        if seen.len() == ws.x.len() {
            knower.observe(q, &seen)?;
        }
    }
    Ok(())
}

/// The joint ranges the two-arm cell works in on a real body: those the shipped TX90L links
/// schema was babbled in.
pub fn pair_cell_ranges() -> Result<Vec<crate::kinematics::Limits>> {
    let shipped = crate::schema::shipped::load(crate::schema::shipped::TX90L_LINKS)?;
    crate::schema::eval::training_ranges(&shipped)
        .ok_or_else(|| Error::Invalid("the shipped TX90L links schema records no ranges".into()))
}

/// The camera as the pusher of `scene` sees through it in its own base frame B (seen there =
/// B⁻¹ · C · B · x): what a schema of the pusher is learnt from.
pub fn camera_of_pusher(camera: &Camera, scene: &Scene) -> Result<Camera> {
    let p = scene
        .pusher
        .as_ref()
        .ok_or_else(|| Error::Invalid(format!("scene '{}' has no [pusher]", scene.name)))?;
    let b = Isometry3::from_parts(
        nalgebra::Translation3::new(
            p.base_mm[0] * 1e-3,
            p.base_mm[1] * 1e-3,
            p.base_mm[2] * 1e-3,
        ),
        nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Vector3::z_axis(),
            p.yaw_deg.to_radians(),
        ),
    );
    Ok(Camera {
        pose: b.inverse() * camera.pose * b,
        ..camera.clone()
    })
}

/// How the reaches on a real body run: from the iCub's start on an iCub (mid-limits on any
/// other robot), to the first point, with ten seeded restarts.
pub(crate) fn seen_reach(body: &RealBody, net: &PmpNetwork) -> (Vec<f64>, BatchParams) {
    let q0 = if body.nominal.model().name.starts_with("icub") {
        preset::icub_start(net)
    } else {
        net.limits.iter().map(|l| l.mid()).collect()
    };
    let params = BatchParams {
        relax: RelaxParams::default(),
        points: vec![net.points[0].clone()],
        stiffness: Stiffness::Isotropic(1.0),
        joint_field: JointField::default(),
        restarts: net.random_postures(10, 1),
    };
    (q0, params)
}
