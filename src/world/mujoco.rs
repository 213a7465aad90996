//! The physical world: MuJoCo (through mujoco-rs) integrates the body's dynamics under gravity,
//! position servos with finite gains, joint damping, friction and contact, and renders the
//! camera's frames offscreen (EGL, headless); the markers are found in the pixels
//! ([`super::detect`]). The encoders read the simulated joints (offset where an encoder has
//! slipped); nothing else of the simulation reaches the learner or the controller. Its ground
//! truth answers only as a [`Referee`].

use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::detect::{self, DetectParams};
pub use super::parts::PartsSpec;
use super::{Image, Look, PartsReferee, PartsWorld, Referee, Seating, Watch, World};
use crate::error::{Error, Result};
use crate::observe::feasible::{Pinhole, View};

/// How a MuJoCo model is read as a robot: which joints are driven (each by a position servo on
/// it), which geoms are the markers, which camera looks, and where the robot believes that
/// camera stands.
#[derive(Debug, Clone)]
pub struct MujocoSpec {
    /// Names the model in errors (its file, or what wrote it).
    pub source: String,
    /// The driven joints (the description's chain joints, by name in the model).
    pub joints: Vec<String>,
    /// The observed points; marker `k` is the geom [`super::mjcf::marker_geom`] of it, coloured
    /// [`detect::PALETTE`]`[k]`.
    pub markers: Vec<String>,
    /// The camera's name in the model.
    pub camera: String,
    /// Image size (pixels).
    pub width: usize,
    /// Image size (pixels).
    pub height: usize,
    /// The camera's pose in the robot's base frame as the robot is told it (x right, y up,
    /// looking along −z); seen positions are put in the base frame through it.
    pub stated_camera: Isometry3<f64>,
    /// Per driven joint (rad or m): the joint sits at the encoder's reading plus this.
    pub encoder_offset: Vec<f64>,
    /// The posture (encoder readings) a reset starts from.
    pub start: Vec<f64>,
    /// The markers' size and when a blob is trusted.
    pub detect: DetectParams,
    /// The depth camera's noise: each depth pixel's 1σ (m) at 1 m, growing as the square of
    /// its depth, as a stereo camera's does; 0 keeps MuJoCo's exact depth.
    pub depth_noise: f64,
    /// Seeds the depth noise.
    pub depth_seed: u64,
    /// The assembly's parts and gripper, when the model has them ([`super::mjcf::write_cell`]).
    pub parts: Option<PartsSpec>,
    /// The name prefix of the other arm's links (`pusher/`), whose contacts with the box are a
    /// push, not a collision, while [`PartsWorld::allow_push`] allows one.
    pub pusher: Option<String>,
}

/// Ids of a written cell's parts in the model.
#[derive(Debug, Clone, Copy)]
struct PartIds {
    spec: PartsSpec,
    fuse: usize,
    fuse_qpos: usize,
    fuse_dof: usize,
    fuse_box: usize,
    box_qpos: usize,
    box_dof: usize,
    grip: usize,
    hand: usize,
    hand_marker: usize,
}

/// A robot in MuJoCo: the model, its state, and the camera's renderer.
pub struct MujocoWorld {
    spec: MujocoSpec,
    data: MjData<Box<MjModel>>,
    renderer: Option<MjRenderer>,
    qpos: Vec<usize>,
    servos: Vec<usize>,
    geoms: Vec<usize>,
    camera: usize,
    pinhole: Pinhole,
    last: Option<Image>,
    depth: Vec<f32>,
    drawn: Vec<bool>,
    noise: ChaCha8Rng,
    detections: Vec<Option<detect::Detection>>,
    parts: Option<PartIds>,
    /// Per geom: 0 a robot link, 1 the environment, 2 the box, 3 the fuse, 4 a marker.
    geom_class: Vec<u8>,
    pushing: bool,
    watch: Watch,
}

impl std::fmt::Debug for MujocoWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MujocoWorld")
            .field("source", &self.spec.source)
            .field("joints", &self.spec.joints)
            .field("markers", &self.spec.markers)
            .finish()
    }
}

fn world_error(spec: &MujocoSpec, message: String) -> Error {
    Error::World {
        file: spec.source.clone(),
        message,
    }
}

impl MujocoWorld {
    /// The world of the MJCF (or URDF) text `xml`, read as `spec` says.
    pub fn from_xml_text(xml: &str, spec: MujocoSpec) -> Result<MujocoWorld> {
        let model = MjModel::from_xml_string(xml)
            .map_err(|e| world_error(&spec, format!("MuJoCo refused the model: {e}")))?;
        MujocoWorld::of_model(model, spec)
    }

    /// The world of a MuJoCo model file (MJCF or URDF; its assets relative to it).
    pub fn from_file(path: &std::path::Path, spec: MujocoSpec) -> Result<MujocoWorld> {
        let model = MjModel::from_xml(path)
            .map_err(|e| world_error(&spec, format!("MuJoCo refused {}: {e}", path.display())))?;
        MujocoWorld::of_model(model, spec)
    }

    fn of_model(mut model: MjModel, spec: MujocoSpec) -> Result<MujocoWorld> {
        // The detector takes each pixel's colour as it is: multisampled edges would only blend
        // (and shrink) the blobs, at 3 to 4 times the render time of a software rasteriser.
        model.vis_mut().quality.offsamples = 0;
        let n = spec.joints.len();
        if spec.encoder_offset.len() != n || spec.start.len() != n {
            return Err(world_error(
                &spec,
                format!(
                    "{n} joints, {} encoder offsets and {} start values",
                    spec.encoder_offset.len(),
                    spec.start.len()
                ),
            ));
        }
        if !(spec.depth_noise.is_finite() && (0.0..=0.1).contains(&spec.depth_noise)) {
            return Err(world_error(
                &spec,
                format!(
                    "depth noise {} m at 1 m is not in [0, 0.1]",
                    crate::io::shown(spec.depth_noise)
                ),
            ));
        }
        let (qpos, servos) = joint_ids(&model, &spec)?;
        let geoms = marker_geoms(&model, &spec)?;
        if spec.markers.len() > detect::PALETTE.len() {
            return Err(world_error(
                &spec,
                format!(
                    "{} markers; at most {}",
                    spec.markers.len(),
                    detect::PALETTE.len()
                ),
            ));
        }
        let camera = model
            .name_to_id(MjtObjBase::mjOBJ_CAMERA, &spec.camera)
            .ok_or_else(|| {
                world_error(&spec, format!("the model has no camera '{}'", spec.camera))
            })?;
        let vis = &model.vis().global;
        if spec.width == 0
            || spec.height == 0
            || spec.width > vis.offwidth as usize
            || spec.height > vis.offheight as usize
        {
            return Err(world_error(
                &spec,
                format!(
                    "a {}×{} camera needs <visual><global offwidth offheight> at least that large (the model has {}×{})",
                    spec.width, spec.height, vis.offwidth, vis.offheight
                ),
            ));
        }
        let pinhole = Pinhole {
            width: spec.width,
            height: spec.height,
            fovy: model.cam_fovy()[camera].to_radians(),
        };
        let parts = match spec.parts {
            None => None,
            Some(p) => Some(part_ids(&model, &spec, p)?),
        };
        let geom_class = geom_classes(&model, &spec, parts);
        let data = MjData::new(Box::new(model));
        let noise = ChaCha8Rng::seed_from_u64(spec.depth_seed);
        let mut world = MujocoWorld {
            spec,
            data,
            renderer: None,
            qpos,
            servos,
            geoms,
            camera,
            pinhole,
            last: None,
            depth: Vec::new(),
            drawn: Vec::new(),
            noise,
            detections: Vec::new(),
            parts,
            geom_class,
            watch: Watch::default(),
            pushing: false,
        };
        world.reset()?;
        Ok(world)
    }

    /// The body changed under the running simulation (a tool welded on, a link bent): the model
    /// `xml` replaces the current one, the joints keeping their positions, speeds, commands and
    /// the time. Its joints, markers and camera must be the same.
    pub fn reload(&mut self, xml: &str) -> Result<()> {
        let model = MjModel::from_xml_string(xml).map_err(|e| {
            world_error(&self.spec, format!("MuJoCo refused the changed model: {e}"))
        })?;
        let mut next = MujocoWorld::of_model(model, self.spec.clone())?;
        if next.data.qpos().len() != self.data.qpos().len() {
            return Err(world_error(
                &self.spec,
                "the changed model has other joints than the running one".into(),
            ));
        }
        next.data.qpos_mut().copy_from_slice(self.data.qpos());
        next.data.qvel_mut().copy_from_slice(self.data.qvel());
        next.data.ctrl_mut().copy_from_slice(self.data.ctrl());
        next.data.set_time(self.data.time());
        next.data.forward();
        next.renderer = self.renderer.take();
        *self = next;
        Ok(())
    }

    /// An encoder slipped: from now on each driven joint sits at its reading plus `offset`
    /// (rad or m); the servos, which act on the readings, hold the joints where they were.
    pub fn set_encoder_offset(&mut self, offset: &[f64]) -> Result<()> {
        if offset.len() != self.spec.joints.len() || !offset.iter().all(|v| v.is_finite()) {
            return Err(world_error(
                &self.spec,
                format!(
                    "{} finite encoder offsets, got {offset:?}",
                    self.spec.joints.len()
                ),
            ));
        }
        let mut reading = vec![0.0; offset.len()];
        self.encoders(&mut reading)?;
        let target: Vec<f64> = self
            .servos
            .iter()
            .zip(&self.spec.encoder_offset)
            .map(|(&a, o)| self.data.ctrl()[a] - o)
            .collect();
        self.spec.encoder_offset = offset.to_vec();
        self.set_servos(&target);
        Ok(())
    }

    /// What a look costs (for judging speed): the wall time of one frame rendered and read
    /// back (RGB and depth, the depth's noise drawn, ms) with `samples` multisamples a pixel (MuJoCo's default is 4,
    /// this world renders with none), and of the detector on it (ms), each the mean over
    /// `frames` frames of the current state.
    pub fn frame_cost(&mut self, samples: usize, frames: usize) -> Result<(f64, f64)> {
        let mut model = self.data.model().clone();
        model.vis_mut().quality.offsamples = samples.min(16) as i32;
        let mut r = make_renderer(&self.spec, &model, self.camera)?;
        let failed = |e: mujoco_rs::renderer::RendererError| {
            world_error(&self.spec, format!("rendering failed: {e}"))
        };
        self.data.forward();
        r.sync_data(&mut self.data).map_err(failed)?;
        r.render().map_err(failed)?;
        let (mut render, mut find) = (0.0, 0.0);
        for _ in 0..frames.max(1) {
            let t = std::time::Instant::now();
            r.sync_data(&mut self.data).map_err(failed)?;
            r.render().map_err(failed)?;
            noisy_depth(
                r.depth_flat().unwrap_or_default(),
                r.rgb_flat().unwrap_or_default(),
                self.spec.width,
                self.spec.depth_noise,
                &mut self.noise,
                &mut self.drawn,
                &mut self.depth,
            );
            render += t.elapsed().as_secs_f64();
            let t = std::time::Instant::now();
            let rgb = r.rgb_flat().unwrap_or_default();
            for k in 0..self.spec.markers.len() {
                std::hint::black_box(detect::find(
                    &self.pinhole,
                    rgb,
                    &self.depth,
                    k,
                    &self.spec.detect,
                ));
            }
            find += t.elapsed().as_secs_f64();
        }
        let n = frames.max(1) as f64;
        Ok((render / n * 1e3, find / n * 1e3))
    }

    /// The camera's intrinsics.
    pub fn pinhole(&self) -> Pinhole {
        self.pinhole
    }

    /// What the last look found of each marker in the pixels (camera frame).
    pub fn detections(&self) -> &[Option<detect::Detection>] {
        &self.detections
    }

    /// Contacts between geoms now, as MuJoCo found them (for judging).
    pub fn contacts(&self) -> usize {
        self.data.ffi().ncon as usize
    }

    /// The true camera's pose in MuJoCo's world frame (for judging).
    fn true_camera(&self) -> Isometry3<f64> {
        let p = self.data.cam_xpos()[self.camera];
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_rotation_matrix(&rotation(&self.data.cam_xmat()[self.camera])),
        )
    }

    /// Where the servos are driving the joints (the encoders' targets).
    fn set_servos(&mut self, target: &[f64]) {
        let ctrl = self.data.ctrl_mut();
        for ((&a, t), o) in self
            .servos
            .iter()
            .zip(target)
            .zip(&self.spec.encoder_offset)
        {
            ctrl[a] = t + o;
        }
    }
}

impl World for MujocoWorld {
    fn joints(&self) -> &[String] {
        &self.spec.joints
    }

    fn view(&self) -> Option<View> {
        let radius = self
            .geoms
            .iter()
            .map(|&g| self.data.model().geom_size()[g][0])
            .fold(0.0, f64::max);
        Some(View::of_camera(
            self.spec.stated_camera,
            self.pinhole,
            radius,
        ))
    }

    fn markers(&self) -> &[String] {
        &self.spec.markers
    }

    fn command(&mut self, target: &[f64]) -> Result<()> {
        if target.len() != self.spec.joints.len() || !target.iter().all(|v| v.is_finite()) {
            return Err(world_error(
                &self.spec,
                format!(
                    "a command of {} finite values for joints {:?}, got {:?}",
                    self.spec.joints.len(),
                    self.spec.joints,
                    target
                ),
            ));
        }
        self.set_servos(target);
        Ok(())
    }

    fn advance(&mut self, seconds: f64) -> Result<()> {
        let dt = self.data.model().opt().timestep;
        let steps = (seconds / dt).round().max(0.0) as u64;
        for _ in 0..steps {
            self.data.step();
            if self.parts.is_some() {
                self.watch_contacts();
            }
        }
        if !self.data.qpos().iter().all(|v| v.is_finite()) {
            return Err(world_error(
                &self.spec,
                "the simulation diverged (non-finite joint positions); lower the servo gains or the time step".into(),
            ));
        }
        Ok(())
    }

    fn time(&self) -> f64 {
        self.data.time()
    }

    fn encoders(&mut self, q: &mut [f64]) -> Result<()> {
        let qpos = self.data.qpos();
        for ((out, &a), o) in q.iter_mut().zip(&self.qpos).zip(&self.spec.encoder_offset) {
            *out = qpos[a] - o;
        }
        Ok(())
    }

    fn look(&mut self) -> Result<Look> {
        self.data.forward();
        let (w, h) = (self.spec.width, self.spec.height);
        let pinhole = self.pinhole;
        let params = self.spec.detect;
        let n_markers = self.spec.markers.len();
        let stated = self.spec.stated_camera;
        if self.renderer.is_none() {
            self.renderer = Some(make_renderer(&self.spec, self.data.model(), self.camera)?);
        }
        let r = self.renderer.as_mut().expect("made above");
        let failed = |e: mujoco_rs::renderer::RendererError| {
            world_error(&self.spec, format!("rendering failed: {e}"))
        };
        r.sync_data(&mut self.data).map_err(failed)?;
        r.render().map_err(failed)?;
        let mut rgb = self.last.take().map(|i| i.rgb).unwrap_or_default();
        rgb.clear();
        rgb.extend_from_slice(r.rgb_flat().unwrap_or_default());
        noisy_depth(
            r.depth_flat().unwrap_or_default(),
            &rgb,
            w,
            self.spec.depth_noise,
            &mut self.noise,
            &mut self.drawn,
            &mut self.depth,
        );
        let depth = &self.depth;
        self.detections.clear();
        self.detections
            .extend((0..n_markers).map(|k| detect::find(&pinhole, &rgb, depth, k, &params)));
        let markers = self
            .detections
            .iter()
            .map(|d| {
                d.map(|d| {
                    let p = stated * Point3::from(d.point);
                    [p.x, p.y, p.z]
                })
            })
            .collect();
        // The stated rotation turns the camera frame's covariance into the base frame's.
        let turn = stated.rotation.to_rotation_matrix().into_inner();
        let noise = self
            .detections
            .iter()
            .map(|d| {
                d.map(|d| {
                    let c =
                        turn * nalgebra::Matrix3::from_row_slice(&d.covariance) * turn.transpose();
                    let mut out = [0.0; 9];
                    for a in 0..3 {
                        for b in 0..3 {
                            out[3 * a + b] = c[(a, b)];
                        }
                    }
                    out
                })
            })
            .collect();
        self.last = Some(Image {
            width: w,
            height: h,
            rgb,
        });
        Ok(Look { markers, noise })
    }

    fn frame(&self) -> Option<Image> {
        self.last.clone()
    }

    fn reset(&mut self) -> Result<()> {
        self.data.reset();
        if let Some(p) = self.parts {
            self.data.eq_active_mut()[p.grip] = false;
        }
        let start = self.spec.start.clone();
        for ((&a, s), o) in self.qpos.iter().zip(&start).zip(&self.spec.encoder_offset) {
            self.data.qpos_mut()[a] = s + o;
        }
        self.set_servos(&start);
        self.data.forward();
        Ok(())
    }
}

impl Referee for MujocoWorld {
    fn true_markers(&mut self, x: &mut [f64]) -> Result<()> {
        self.data.forward();
        let to_believed = self.spec.stated_camera * self.true_camera().inverse();
        for (out, &g) in x.chunks_exact_mut(3).zip(&self.geoms) {
            let p = self.data.geom_xpos()[g];
            let b = to_believed * Point3::new(p[0], p[1], p[2]);
            out.copy_from_slice(&[b.x, b.y, b.z]);
        }
        Ok(())
    }

    fn true_joint_positions(&mut self, x: &mut [f64]) -> Result<bool> {
        self.data.forward();
        let to_believed = self.spec.stated_camera * self.true_camera().inverse();
        for (out, name) in x.chunks_exact_mut(3).zip(&self.spec.joints) {
            let j = self
                .data
                .model()
                .name_to_id(MjtObjBase::mjOBJ_JOINT, name)
                .ok_or_else(|| world_error(&self.spec, format!("no joint '{name}'")))?;
            let p = self.data.xanchor()[j];
            let b = to_believed * Point3::new(p[0], p[1], p[2]);
            out.copy_from_slice(&[b.x, b.y, b.z]);
        }
        Ok(true)
    }
}

/// Each driven joint's position address and the actuator that drives it.
fn joint_ids(model: &MjModel, spec: &MujocoSpec) -> Result<(Vec<usize>, Vec<usize>)> {
    let n = spec.joints.len();
    let mut qpos = Vec::with_capacity(n);
    let mut servos = Vec::with_capacity(n);
    for name in &spec.joints {
        let j = model
            .name_to_id(MjtObjBase::mjOBJ_JOINT, name)
            .ok_or_else(|| world_error(spec, format!("the model has no joint '{name}'")))?;
        qpos.push(model.jnt_qposadr()[j] as usize);
        let servo = (0..model.ffi().nu as usize)
            .find(|&a| {
                model.actuator_trnid()[a][0] as usize == j
                    && model.actuator_trntype()[a] == MjtTrn::mjTRN_JOINT
            })
            .ok_or_else(|| world_error(spec, format!("no actuator drives joint '{name}'")))?;
        servos.push(servo);
    }
    Ok((qpos, servos))
}

/// The geom of each marker.
fn marker_geoms(model: &MjModel, spec: &MujocoSpec) -> Result<Vec<usize>> {
    let mut geoms = Vec::with_capacity(spec.markers.len());
    for p in &spec.markers {
        let g = super::mjcf::marker_geom(p);
        geoms.push(
            model
                .name_to_id(MjtObjBase::mjOBJ_GEOM, &g)
                .ok_or_else(|| {
                    world_error(
                        spec,
                        format!("the model has no marker geom '{g}' for point '{p}'"),
                    )
                })?,
        );
    }
    Ok(geoms)
}

/// What each geom is to the contact watch: 0 the robot, 1 the scene, 2 the box, 3 the fuse,
/// 4 a marker (no contact), 5 the pusher.
fn geom_classes(model: &MjModel, spec: &MujocoSpec, parts: Option<PartIds>) -> Vec<u8> {
    (0..model.ffi().ngeom as usize)
        .map(|g| {
            let b = model.geom_bodyid()[g] as usize;
            let name = model.id_to_name(MjtObjBase::mjOBJ_BODY, b).unwrap_or("");
            if model.geom_contype()[g] == 0 && model.geom_conaffinity()[g] == 0 {
                4
            } else if spec.pusher.as_ref().is_some_and(|p| {
                name.strip_prefix("link:")
                    .or(name.strip_prefix("base:"))
                    .is_some_and(|n| n.starts_with(p.as_str()))
            }) {
                5
            } else if name.starts_with("link:") || name.starts_with("base:") {
                0
            } else if parts.is_some_and(|p| p.fuse_box == b) {
                2
            } else if parts.is_some_and(|p| p.fuse == b) {
                3
            } else {
                1
            }
        })
        .collect()
}

fn part_ids(model: &MjModel, spec: &MujocoSpec, p: PartsSpec) -> Result<PartIds> {
    use super::mjcf::{FUSE, GRIP};
    let id = |kind, name: &str, what: &str| {
        model
            .name_to_id(kind, name)
            .ok_or_else(|| world_error(spec, format!("the model has no {what} '{name}'")))
    };
    let fuse = id(MjtObjBase::mjOBJ_BODY, FUSE, "body")?;
    let fuse_box = id(MjtObjBase::mjOBJ_BODY, "fuse-box", "body")?;
    let free = |body: usize, name: &str| -> Result<(usize, usize)> {
        let j = id(MjtObjBase::mjOBJ_JOINT, name, "free joint")?;
        if model.jnt_bodyid()[j] as usize != body || model.jnt_type()[j] != MjtJoint::mjJNT_FREE {
            return Err(world_error(
                spec,
                format!("'{name}' is not its body's free joint"),
            ));
        }
        Ok((
            model.jnt_qposadr()[j] as usize,
            model.jnt_dofadr()[j] as usize,
        ))
    };
    let (fuse_qpos, fuse_dof) = free(fuse, FUSE)?;
    let (box_qpos, box_dof) = free(fuse_box, "fuse-box")?;
    let grip = id(MjtObjBase::mjOBJ_EQUALITY, GRIP, "gripper constraint")?;
    let hand = model.eq_obj1id()[grip] as usize;
    let marker = spec
        .markers
        .first()
        .ok_or_else(|| world_error(spec, "a gripper needs the hand's marker first".into()))?;
    let hand_marker = id(
        MjtObjBase::mjOBJ_GEOM,
        &super::mjcf::marker_geom(marker),
        "marker geom",
    )?;
    Ok(PartIds {
        spec: p,
        fuse,
        fuse_qpos,
        fuse_dof,
        fuse_box,
        box_qpos,
        box_dof,
        grip,
        hand,
        hand_marker,
    })
}

fn rotation(m: &[f64; 9]) -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(
        m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8],
    ))
}

fn body_pose(data: &MjData<Box<MjModel>>, b: usize) -> Isometry3<f64> {
    let p = data.xpos()[b];
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_rotation_matrix(&rotation(&data.xmat()[b])),
    )
}

impl MujocoWorld {
    fn parts_or_err(&self) -> Result<PartIds> {
        self.parts.ok_or_else(|| {
            world_error(
                &self.spec,
                "this world has no assembly parts (fuse, box, gripper)".into(),
            )
        })
    }

    fn place_parts_now(&mut self, fuse_xy: [f64; 2], box_xy: [f64; 2]) -> Result<()> {
        let p = self.parts_or_err()?;
        if !fuse_xy.iter().chain(&box_xy).all(|v| v.is_finite()) {
            return Err(world_error(
                &self.spec,
                format!("parts placed at {fuse_xy:?} and {box_xy:?}"),
            ));
        }
        let qpos0: Vec<f64> = self.data.model().qpos0().to_vec();
        for (adr, dof, xy) in [
            (p.fuse_qpos, p.fuse_dof, fuse_xy),
            (p.box_qpos, p.box_dof, box_xy),
        ] {
            let q = self.data.qpos_mut();
            q[adr] = xy[0];
            q[adr + 1] = xy[1];
            q[adr + 2] = qpos0[adr + 2];
            q[adr + 3..adr + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
            self.data.qvel_mut()[dof..dof + 6].fill(0.0);
        }
        self.data.eq_active_mut()[p.grip] = false;
        self.data.forward();
        Ok(())
    }

    /// Closing catches the fuse's knob when it is within [`PartsSpec::catch`] of where the
    /// gripper holds, under the hand's marker, and pulls it there.
    fn grip_now(&mut self, close: bool) -> Result<bool> {
        let p = self.parts_or_err()?;
        self.data.forward();
        if !close {
            self.data.eq_active_mut()[p.grip] = false;
            return Ok(false);
        }
        let m = self.data.geom_xpos()[p.hand_marker];
        let held = Point3::new(m[0], m[1], m[2] - p.spec.gap);
        let fuse = body_pose(&self.data, p.fuse);
        let knob = fuse * Point3::from(p.spec.knob);
        if (knob - held).norm() > p.spec.catch {
            return Ok(false);
        }
        let in_hand = body_pose(&self.data, p.hand).inverse() * held;
        // SAFETY: only the values of the gripper's equality data change (its two anchors); no
        // size, index or address of the model does.
        let eq = unsafe { self.data.model_mut().eq_data_mut() };
        eq[p.grip][..3].copy_from_slice(&[in_hand.x, in_hand.y, in_hand.z]);
        eq[p.grip][3..6].copy_from_slice(&p.spec.knob);
        self.data.eq_active_mut()[p.grip] = true;
        Ok(true)
    }

    /// Whether the gripper holds the fuse.
    pub fn gripping(&self) -> bool {
        self.parts.is_some_and(|p| self.data.eq_active()[p.grip])
    }

    fn seating_now(&mut self) -> Result<Seating> {
        let p = self.parts_or_err()?;
        self.data.forward();
        let fuse = body_pose(&self.data, p.fuse);
        let fuse_box = body_pose(&self.data, p.fuse_box);
        let in_box = fuse_box.inverse() * fuse;
        let bottom = in_box * Point3::new(0.0, 0.0, -0.5 * p.spec.fuse_height);
        let axis = in_box.rotation * nalgebra::Vector3::z();
        let top = p.spec.box_height;
        Ok(Seating {
            depth: top - bottom.z,
            across: [bottom.x, bottom.y],
            tilt_deg: axis.z.clamp(-1.0, 1.0).acos().to_degrees(),
            above_floor: bottom.z - (top - p.spec.hole_depth),
        })
    }

    fn watch_contacts(&mut self) {
        let class = |g: i32| self.geom_class.get(g as usize).copied().unwrap_or(1);
        let n = self.data.ffi().ncon as usize;
        for c in 0..n {
            let con = &self.data.contact()[c];
            let (a, b) = (class(con.geom[0]), class(con.geom[1]));
            let pair = (a.min(b), a.max(b));
            // The other arm's links count as the robot's, but for the box while it pushes.
            let pair = match pair {
                (2, 5) if self.pushing => continue,
                (3, 5) => (0, 1),
                (x, 5) => (0, x),
                p => p,
            };
            if pair == (2, 3) {
                let f = self.data.contact_force(c)[0];
                self.watch.max_fuse_box_n = self.watch.max_fuse_box_n.max(f);
            } else if pair.0 == 0 && pair.1 != 3 && pair.1 != 4 {
                self.watch.robot_contacts += 1;
                if self.watch.first_robot_contact.is_none() {
                    let model = self.data.model();
                    let name = |g: i32| {
                        let b = model.geom_bodyid()[g as usize] as usize;
                        let n = model
                            .id_to_name(MjtObjBase::mjOBJ_BODY, b)
                            .unwrap_or("world");
                        let gn = model
                            .id_to_name(MjtObjBase::mjOBJ_GEOM, g as usize)
                            .unwrap_or("");
                        if gn.is_empty() {
                            n.to_string()
                        } else {
                            format!("{n}/{gn}")
                        }
                    };
                    self.watch.first_robot_contact = Some((name(con.geom[0]), name(con.geom[1])));
                }
            }
        }
    }
}

impl PartsWorld for MujocoWorld {
    fn place_parts(&mut self, fuse_xy: [f64; 2], box_xy: [f64; 2]) -> Result<()> {
        self.place_parts_now(fuse_xy, box_xy)
    }

    fn grip(&mut self, close: bool) -> Result<bool> {
        self.grip_now(close)
    }

    fn allow_push(&mut self, allowed: bool) {
        self.pushing = allowed;
    }
}

impl PartsReferee for MujocoWorld {
    fn seating(&mut self) -> Result<Seating> {
        self.seating_now()
    }

    fn reset_watch(&mut self) {
        self.watch = Watch::default();
    }

    fn watch(&self) -> Watch {
        self.watch.clone()
    }
}

/// The depth image the camera gives: the rendered `exact` one (m along the view), each pixel
/// off by a normal error of `sigma` (m) at 1 m, times the square of its depth. The error is
/// drawn where the detector reads depths, the pixels of a saturated colour (every marker's)
/// and their neighbours; no one reads the others. `drawn` is scratch, a flag a pixel.
fn noisy_depth(
    exact: &[f32],
    rgb: &[u8],
    width: usize,
    sigma: f64,
    rng: &mut ChaCha8Rng,
    drawn: &mut Vec<bool>,
    out: &mut Vec<f32>,
) {
    out.clear();
    out.extend_from_slice(exact);
    if sigma <= 0.0 || rgb.len() != 3 * exact.len() {
        return;
    }
    drawn.clear();
    drawn.resize(exact.len(), false);
    let n = exact.len();
    for (i, p) in rgb.chunks_exact(3).enumerate() {
        let (hi, lo) = (p.iter().max(), p.iter().min());
        if !matches!((hi, lo), (Some(&h), Some(&l)) if h >= 150 && l <= 90) {
            continue;
        }
        let around = [
            Some(i),
            i.checked_sub(1),
            Some(i + 1),
            i.checked_sub(width),
            Some(i + width),
        ];
        for k in around.into_iter().flatten().filter(|&k| k < n) {
            if std::mem::replace(&mut drawn[k], true) || !out[k].is_finite() {
                continue;
            }
            let z = out[k] as f64;
            let e: f64 = rng.sample(rand_distr::StandardNormal);
            out[k] = (z + sigma * z * z * e) as f32;
        }
    }
}

/// Where the true camera stands in the world frame, and what the detector would see of a
/// marker's centre: its projection (pixels), for checking the detector against the truth.
pub fn projected_marker(world: &mut MujocoWorld, k: usize) -> Option<[f64; 2]> {
    world.data.forward();
    let g = *world.geoms.get(k)?;
    let p = world.data.geom_xpos()[g];
    let c = world.true_camera().inverse() * Point3::new(p[0], p[1], p[2]);
    world.pinhole.project([c.x, c.y, c.z]).map(|(uv, _)| uv)
}

fn make_renderer(spec: &MujocoSpec, model: &MjModel, camera: usize) -> Result<MjRenderer> {
    MjRenderer::builder()
        .width(spec.width as u32)
        .height(spec.height as u32)
        .rgb(true)
        .depth(true)
        .camera(MjvCamera::new_fixed(camera))
        .build(model)
        .map_err(|e| {
            world_error(
                spec,
                format!(
                    "no offscreen renderer ({e}); headless rendering needs EGL: \
                     apt-get install libegl1 libegl-mesa0 libgl1 libgbm1"
                ),
            )
        })
}
