//! The physical world: MuJoCo (through mujoco-rs) integrates the body's dynamics under gravity,
//! position servos with finite gains, joint damping, friction and contact, and renders the
//! camera's frames offscreen (EGL, headless); the markers are found in the pixels
//! ([`super::detect`]). The encoders read the simulated joints (offset where an encoder has
//! slipped); nothing else of the simulation reaches the learner or the controller. Its ground
//! truth answers only as a [`Referee`].

use std::sync::Arc;

use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion};

use super::detect::{self, DetectParams, Pinhole};
use super::{Image, Look, Referee, World};
use crate::error::{Error, Result};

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
}

/// A robot in MuJoCo: the model, its state, and the camera's renderer.
pub struct MujocoWorld {
    spec: MujocoSpec,
    data: MjData<Arc<MjModel>>,
    renderer: Option<MjRenderer>,
    qpos: Vec<usize>,
    servos: Vec<usize>,
    geoms: Vec<usize>,
    camera: usize,
    pinhole: Pinhole,
    last: Option<Image>,
    detections: Vec<Option<detect::Detection>>,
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
        let mut qpos = Vec::with_capacity(n);
        let mut servos = Vec::with_capacity(n);
        for name in &spec.joints {
            let j = model
                .name_to_id(MjtObjBase::mjOBJ_JOINT, name)
                .ok_or_else(|| world_error(&spec, format!("the model has no joint '{name}'")))?;
            qpos.push(model.jnt_qposadr()[j] as usize);
            let servo = (0..model.ffi().nu as usize)
                .find(|&a| {
                    model.actuator_trnid()[a][0] as usize == j
                        && model.actuator_trntype()[a] == MjtTrn::mjTRN_JOINT
                })
                .ok_or_else(|| world_error(&spec, format!("no actuator drives joint '{name}'")))?;
            servos.push(servo);
        }
        let mut geoms = Vec::with_capacity(spec.markers.len());
        for p in &spec.markers {
            let g = super::mjcf::marker_geom(p);
            geoms.push(
                model
                    .name_to_id(MjtObjBase::mjOBJ_GEOM, &g)
                    .ok_or_else(|| {
                        world_error(
                            &spec,
                            format!("the model has no marker geom '{g}' for point '{p}'"),
                        )
                    })?,
            );
        }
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
        let model = Arc::new(model);
        let data = MjData::new(model.clone());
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
            detections: Vec::new(),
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
    /// back (RGB and depth, ms) with `samples` multisamples a pixel (MuJoCo's default is 4,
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
            render += t.elapsed().as_secs_f64();
            let t = std::time::Instant::now();
            let (rgb, depth) = (
                r.rgb_flat().unwrap_or_default(),
                r.depth_flat().unwrap_or_default(),
            );
            for k in 0..self.spec.markers.len() {
                std::hint::black_box(detect::find(
                    &self.pinhole,
                    rgb,
                    depth,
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
        let m = self.data.cam_xmat()[self.camera];
        let r = Matrix3::new(m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8]);
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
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
        let depth = r.depth_flat().unwrap_or_default();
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
        self.last = Some(Image {
            width: w,
            height: h,
            rgb,
        });
        Ok(Look { markers })
    }

    fn frame(&self) -> Option<Image> {
        self.last.clone()
    }

    fn reset(&mut self) -> Result<()> {
        self.data.reset();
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
