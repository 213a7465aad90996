//! The assembly's cells as worlds: a world file's true body and a scene's fuse, box and table,
//! in the computed world ([`kinematic_cell`]) or in MuJoCo ([`mujoco_cell`]), each with the
//! arm that inserts, the design the pipeline is told and the layouts its trials are drawn from.
//! [`cell_figures`] learns the arm's schema from the camera in the same world and runs the
//! cell with the description and with it.

use super::physical::{
    Arm, Design, LayoutRanges, PhysicalOutcome, PhysicalParams, Pusher, trials_in,
};
use crate::body::Body;
use crate::error::{Error, Result};
use crate::kinematics::Chain;
use crate::tasks::scene::Scene;
use crate::world::file::{Engine, WorldSetup};
use crate::world::kinematic::KinematicWorld;
use crate::world::mjcf::{self, Parts};
use crate::world::parts::PartsSpec;
use crate::world::{JudgedWorld, PartsReferee, PartsWorld};

/// The name prefix of a two-arm cell's other arm in its MuJoCo world.
pub const PUSHER: &str = "pusher/";

/// What a cell's parts are, in both forms a world and the pipeline need them.
#[derive(Debug, Clone)]
pub struct CellParts {
    /// The table, the box and the fuse as bodies.
    pub parts: Parts,
    /// How the world's gripper takes the fuse.
    pub spec: PartsSpec,
    /// What the pipeline is told of them.
    pub design: Design,
    /// Where the trials' layouts are drawn.
    pub ranges: LayoutRanges,
    /// The world file's scene, the markers kept clear of the links near the parts.
    pub scene: mjcf::Scene,
}

/// A cell: its world, the arm that inserts, the other arm when it can push the box, what the
/// pipeline is told of the parts and where trials' layouts are drawn.
pub struct Cell<W: ?Sized> {
    /// The world, with the parts in it.
    pub world: Box<W>,
    /// The inserting arm.
    pub arm: Arm,
    /// The arm that pushes the box into the inserting arm's reach.
    pub pusher: Option<Pusher>,
    /// The parts as the pipeline knows them.
    pub design: Design,
    /// The trials' layouts.
    pub ranges: LayoutRanges,
}

impl<W: CellWorld + ?Sized> Cell<W> {
    /// `n` trials of the cell, trial `i` on the layout drawn from `seed + i`; `progress(i)`
    /// returns false to stop.
    pub fn trials(
        &mut self,
        n: usize,
        seed: u64,
        params: &PhysicalParams,
        progress: &mut dyn FnMut(usize) -> bool,
    ) -> Result<Vec<PhysicalOutcome>> {
        let c = self;
        trials_in(
            c.world.as_mut(),
            &c.arm,
            c.pusher.as_ref(),
            &c.design,
            &c.ranges,
            n,
            seed,
            params,
            progress,
        )
    }
}

/// The parts of `scene`'s cell for the world of `setup`: sizes from the scene (mm), the
/// table under every layout the scene allows, the box's fiducial on its top edge that faces
/// the camera.
pub fn cell_parts(setup: &WorldSetup, scene: &Scene) -> Result<CellParts> {
    let mr = setup.scene.marker_radius;
    let mm = |v: f64| v * 1e-3;
    let lay = scene.layouts.as_ref();
    let (fx, fy) = lay.map_or(
        (
            [scene.fuse.position_mm[0]; 2],
            [scene.fuse.position_mm[1]; 2],
        ),
        |l| (l.fuse_x_mm, l.fuse_y_mm),
    );
    let (bx, by) = lay.map_or(
        (
            [scene.fuse_box.position_mm[0]; 2],
            [scene.fuse_box.position_mm[1]; 2],
        ),
        |l| (l.box_x_mm, l.box_y_mm),
    );
    let size = scene.fuse_box.size_mm.map(mm);
    let margin = 0.08;
    let lo = [fx[0].min(bx[0]), fy[0].min(by[0])].map(mm);
    let hi = [fx[1].max(bx[1]), fy[1].max(by[1])].map(mm);
    let box_at = scene.fuse_box.position_mm.map(mm);
    let cam = setup.scene.camera.position;
    let (dx, dy) = (cam[0] - box_at[0], cam[1] - box_at[1]);
    let dn = dx.hypot(dy).max(1e-9);
    let reach = 0.5 * size[0].min(size[1]);
    let fiducial = [reach * dx / dn, reach * dy / dn, mr];
    let parts = Parts {
        table_z: mm(scene.table_z_mm),
        table_centre: [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])],
        table_size: [hi[0] - lo[0] + 2.0 * margin, hi[1] - lo[1] + 2.0 * margin],
        fuse_radius: mm(scene.fuse.diameter_mm) / 2.0,
        fuse_height: mm(scene.fuse.height_mm),
        box_size: size,
        hole_half: mm(scene.fuse_box.hole_diameter_mm) / 2.0,
        hole_depth: size[2] * 0.8,
        fiducial,
        fuse_at: scene.fuse.position_mm.map(mm),
        box_at,
    };
    parts.validate(&format!("scene {}", scene.name))?;
    let gap = 2.0 * mr + 0.015;
    let spec = PartsSpec {
        knob: parts.knob(mr),
        gap,
        catch: 0.012,
        fuse_height: parts.fuse_height,
        fuse_radius: parts.fuse_radius,
        box_height: size[2],
        hole_depth: parts.hole_depth,
        hole_half: parts.hole_half,
    };
    let design = Design {
        fuse_height: parts.fuse_height,
        marker_radius: mr,
        gap,
        box_height: size[2],
        hole_depth: parts.hole_depth,
        hole_half: parts.hole_half,
        fuse_radius: parts.fuse_radius,
        fiducial,
        box_half: [0.5 * size[0], 0.5 * size[1]],
    };
    let ranges = LayoutRanges {
        fuse: [fx.map(mm), fy.map(mm)],
        fuse_box: [bx.map(mm), by.map(mm)],
        min_separation: lay.map_or(0.0, |l| mm(l.min_separation_mm)),
    };
    // The hand works close to the parts, seen from afar: its links keep clearer of its marker.
    let cell_scene = mjcf::Scene {
        marker_clearance: setup.scene.marker_clearance.max(2.0 * mr),
        ..setup.scene.clone()
    };
    Ok(CellParts {
        parts,
        spec,
        design,
        ranges,
        scene: cell_scene,
    })
}

/// The inserting arm: the description of `nominal` with its points, or `schema` learnt for it,
/// on the world's first joints.
pub fn arm_of(nominal: &Chain, schema: Option<crate::schema::Schema>) -> Result<Arm> {
    let points: Vec<&str> = nominal.point_names().collect();
    let builder = Body::of_chain(nominal).points(&points);
    let body = match schema {
        Some(s) => builder.schema(s).build()?,
        None => builder.exact().build()?,
    };
    Ok(Arm {
        body,
        joints: (0..nominal.dof()).collect(),
    })
}

/// A cell in the computed world: the true body of `setup`, its camera as `[camera.error]`
/// says, and `scene`'s parts (the other arm of a cell is not in it). `schema`, when given,
/// drives the arm instead of the description.
pub fn kinematic_cell(
    setup: &WorldSetup,
    scene: &Scene,
    schema: Option<crate::schema::Schema>,
) -> Result<Cell<KinematicWorld>> {
    let c = cell_parts(setup, scene)?;
    let world = setup.kinematic()?.with_parts(c.parts, c.spec)?;
    Ok(Cell {
        world: Box::new(world),
        arm: arm_of(&setup.body.nominal, schema)?,
        pusher: None,
        design: c.design,
        ranges: c.ranges,
    })
}

/// A cell in the world `engine` names, behind one type.
pub fn cell(
    engine: Engine,
    setup: &WorldSetup,
    scene: &Scene,
    schema: Option<crate::schema::Schema>,
) -> Result<Cell<dyn CellWorld>> {
    fn boxed<W: CellWorld + 'static>(c: Cell<W>) -> Cell<dyn CellWorld> {
        Cell {
            world: c.world,
            arm: c.arm,
            pusher: c.pusher,
            design: c.design,
            ranges: c.ranges,
        }
    }
    match engine {
        Engine::Kinematic => Ok(boxed(kinematic_cell(setup, scene, schema)?)),
        #[cfg(feature = "mujoco")]
        Engine::Mujoco => Ok(boxed(mujoco_cell(setup, scene, schema)?)),
        #[cfg(not(feature = "mujoco"))]
        Engine::Mujoco => Err(Error::Invalid(format!(
            "{}: the MuJoCo cell needs a bodyschema built with --features mujoco",
            setup.file.display()
        ))),
    }
}

/// A world an assembly runs in, with its judges.
pub trait CellWorld: PartsWorld + PartsReferee + JudgedWorld {}

impl<W: PartsWorld + PartsReferee + JudgedWorld> CellWorld for W {}

/// A cell in MuJoCo: the world (the true body of `setup` with the other arm of `scene`'s cell
/// beside it, the table, the box and the fuse), the design the pipeline is told, and the
/// layouts trials are drawn from. The inserting arm is `setup`'s chain; `schema`, when given,
/// drives it instead of the description.
#[cfg(feature = "mujoco")]
pub fn mujoco_cell(
    setup: &WorldSetup,
    scene: &Scene,
    schema: Option<crate::schema::Schema>,
) -> Result<Cell<crate::world::mujoco::MujocoWorld>> {
    use crate::kinematics::builtin;
    use crate::world::mjcf::{CellRobot, FUSE, HOLE};
    use crate::world::mujoco::{MujocoSpec, MujocoWorld};

    let file = setup.file.display().to_string();
    let bad = |m: String| Error::World {
        file: file.clone(),
        message: m,
    };
    if setup.model.is_some() {
        return Err(bad(
            "an assembly cell is written from the true body; `model =` is not used here".into(),
        ));
    }
    let truth = &setup.body.truth;
    let nominal = &setup.body.nominal;
    let mut robot0 = CellRobot::of_chain(truth);
    let mut joints: Vec<String> = truth.joint_names().map(String::from).collect();
    let mut offsets = setup.body.zero_offset.clone();
    let mut start = setup.start();
    let pusher_model;
    let mut robots = Vec::new();
    let mut pusher = None;
    let mut servos = Servos {
        joints: &mut joints,
        offsets: &mut offsets,
        start: &mut start,
    };
    match (scene.robot.as_str(), &scene.pusher) {
        ("icub", None) => {
            servos.add_left_arm(truth.model(), &mut robot0)?;
            robots.push(robot0);
        }
        (_, Some(p)) => {
            pusher_model = builtin::load(&scene.robot)?;
            let (other, arm) = servos.add_pusher(&pusher_model, p, setup)?;
            pusher = Some(arm);
            robots.push(robot0);
            robots.push(other);
        }
        (r, None) => {
            return Err(bad(format!(
                "scene '{}' ({r}) has no second arm: give an iCub cell or one with [pusher]",
                scene.name
            )));
        }
    }
    let c = cell_parts(setup, scene)?;
    let mr = setup.scene.marker_radius;
    let xml = mjcf::write_cell(&robots, Some(&c.parts), &c.scene)?;
    let mut markers: Vec<String> = truth.point_names().map(String::from).collect();
    if let Some(p) = &pusher {
        let finger = p.arm.body.point_names()[0];
        markers.push(format!("{PUSHER}{finger}"));
    }
    markers.push(FUSE.into());
    markers.push(HOLE.into());
    let spec = MujocoSpec {
        source: format!("{file} (cell {})", scene.name),
        joints: joints.clone(),
        markers,
        camera: mjcf::CAMERA.into(),
        width: setup.scene.camera.width,
        height: setup.scene.camera.height,
        stated_camera: setup.stated_camera()?,
        encoder_offset: offsets,
        start,
        detect: crate::world::detect::DetectParams {
            radius: mr,
            depth_sigma: setup.depth_noise,
            ..Default::default()
        },
        depth_noise: setup.depth_noise,
        depth_seed: setup.camera_error.seed,
        parts: Some(c.spec),
        pusher: pusher.is_some().then(|| PUSHER.to_string()),
    };
    let world = MujocoWorld::from_xml_text(&xml, spec)?;
    Ok(Cell {
        world: Box::new(world),
        arm: arm_of(nominal, schema)?,
        pusher,
        design: c.design,
        ranges: c.ranges,
    })
}

/// The servos of a MuJoCo cell as the world drives them: each joint's name, its encoder's
/// offset and where it starts.
#[cfg(feature = "mujoco")]
use {crate::kinematics::Model, std::sync::Arc};

#[cfg(feature = "mujoco")]
struct Servos<'v> {
    joints: &'v mut Vec<String>,
    offsets: &'v mut Vec<f64>,
    start: &'v mut Vec<f64>,
}

#[cfg(feature = "mujoco")]
impl Servos<'_> {
    /// The iCub's left arm beside the right, on the same torso, holding its start.
    fn add_left_arm(
        &mut self,
        model: &Arc<Model>,
        robot0: &mut crate::world::mjcf::CellRobot<'_>,
    ) -> Result<()> {
        let left = Chain::named(model.clone(), "left_arm")?;
        for (&j, s) in left.joint_indices().iter().zip(left.start_posture()) {
            if !robot0.driven.contains(&j) {
                robot0.driven.push(j);
                self.joints.push(model.joints[j].name.clone());
                self.offsets.push(0.0);
                self.start.push(s);
            }
        }
        Ok(())
    }

    /// The other arm of the pair, its own description `model`, at the scene's base `p`: its
    /// robot in the cell and the pipeline's pusher (its finger a solid marker).
    fn add_pusher<'m>(
        &mut self,
        model: &'m Arc<Model>,
        p: &crate::tasks::scene::Pusher,
        setup: &WorldSetup,
    ) -> Result<(crate::world::mjcf::CellRobot<'m>, Pusher)> {
        use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
        let arm = Chain::named(model.clone(), "arm")?;
        let base = Isometry3::from_parts(
            Translation3::from(Vector3::from(p.base_mm) * 1e-3),
            UnitQuaternion::from_euler_angles(0.0, 0.0, p.yaw_deg.to_radians()),
        );
        for (&j, s) in arm.joint_indices().iter().zip(arm.start_posture()) {
            self.joints
                .push(format!("{PUSHER}{}", model.joints[j].name));
            self.offsets.push(0.0);
            self.start.push(s);
        }
        let first = self.joints.len() - arm.dof();
        let finger = arm.point_names().next().unwrap_or("tcp").to_string();
        let pusher = Pusher {
            arm: Arm {
                body: Body::of_chain(&arm).points(&[&finger]).exact().build()?,
                joints: (first..self.joints.len()).collect(),
            },
            base,
            marker: setup.body.truth.point_names().count(),
            finger_radius: setup.scene.marker_radius,
        };
        let robot = crate::world::mjcf::CellRobot {
            model,
            driven: arm.joint_indices().to_vec(),
            points: vec![finger],
            base,
            prefix: PUSHER.into(),
            solid_markers: true,
        };
        Ok((robot, pusher))
    }
}

/// One cell's trials under one knowledge of the inserting arm.
#[derive(Debug, Clone)]
pub struct CellTrials {
    /// What drove the arm: "description" or "learnt".
    pub driver: &'static str,
    /// Each trial's outcome, in order of its seed.
    pub outcomes: Vec<PhysicalOutcome>,
    /// Wall time of all the trials (s).
    pub wall_seconds: f64,
}

/// The assembly's figures for one cell: the schema learnt from the camera in the arm's own
/// world, then `trials` random layouts run with the description and with it.
#[derive(Debug, Clone)]
pub struct CellFigures {
    /// Complete looks the schema was learnt from.
    pub looks: usize,
    /// Wall time of the babbling and the fit (s).
    pub learn_seconds: f64,
    /// The description's trials, then the learnt schema's.
    pub runs: Vec<CellTrials>,
}

/// Learn the inserting arm's schema from `looks` camera looks in `setup`'s world `engine`,
/// then run `trials` layouts of `scene`'s cell in that world with the description and with the
/// schema (the same layouts for both, seeded from `seed`). `progress(stage, done, of)` returns
/// false to stop.
#[allow(clippy::too_many_arguments)]
pub fn cell_figures(
    setup: &WorldSetup,
    scene: &Scene,
    engine: Engine,
    looks: usize,
    trials: usize,
    seed: u64,
    params: &PhysicalParams,
    progress: &mut dyn FnMut(&str, usize, usize) -> bool,
) -> Result<CellFigures> {
    if looks == 0 || looks > 1_000_000 || trials == 0 || trials > 1_000_000 {
        return Err(Error::Invalid(format!(
            "{looks} looks and {trials} trials: give 1 to 1,000,000 of each"
        )));
    }
    let t0 = std::time::Instant::now();
    let mut arm_world: Box<dyn JudgedWorld> = match engine {
        Engine::Kinematic => Box::new(setup.kinematic()?),
        #[cfg(feature = "mujoco")]
        Engine::Mujoco => Box::new(setup.mujoco()?),
        #[cfg(not(feature = "mujoco"))]
        Engine::Mujoco => {
            return Err(Error::Invalid(format!(
                "{}: the MuJoCo world needs a bodyschema built with --features mujoco",
                setup.file.display()
            )));
        }
    };
    let nominal = &setup.body.nominal;
    // Babbled under the look check (markers in view, links clear), each sighting weighed by
    // the covariance the camera states for it.
    let check = crate::observe::feasible::LookCheck {
        view: arm_world.view(),
        link_radius: Some(setup.scene.link_radius),
    };
    let babbled = crate::world::babble_checked(
        arm_world.as_mut(),
        nominal,
        looks,
        seed,
        &check,
        &params.settle,
        &mut |i| progress("babble", i, looks),
    )?;
    let schema = crate::schema::fit::chain_schema_of_sightings(
        &babbled.observed.data,
        (!babbled.noise.is_empty()).then_some(babbled.noise.as_slice()),
        Some(nominal),
    )?;
    let learn_seconds = t0.elapsed().as_secs_f64();
    let mut runs = Vec::new();
    for (driver, knowledge) in [("description", None), ("learnt", Some(schema))] {
        let mut c = cell(engine, setup, scene, knowledge)?;
        let t = std::time::Instant::now();
        let outcomes = c.trials(trials, seed, params, &mut |i| progress(driver, i, trials))?;
        runs.push(CellTrials {
            driver,
            outcomes,
            wall_seconds: t.elapsed().as_secs_f64(),
        });
    }
    Ok(CellFigures {
        looks: babbled.observed.data.len(),
        learn_seconds,
        runs,
    })
}
