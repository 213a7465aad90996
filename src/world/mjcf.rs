//! A body description written as a MuJoCo model (MJCF): one body per joint, capsules between the
//! joints, position servos with finite gains on the driven joints, coloured spherical markers on
//! the observed points, a camera and lights. The description given is the body's truth (a
//! [`crate::observe::real::RealBody`]'s deviated chain), so the simulated robot is not the
//! nominal one the schema starts from.

use std::fmt::Write;

use nalgebra::{Isometry3, Vector3};

use super::detect::PALETTE;
use crate::error::{Error, Result};
use crate::kinematics::{Chain, JointKind};

/// The servos and the joints' passive dynamics, the same for every driven joint.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Servo {
    /// Position gain (N·m/rad, or N/m for a sliding joint).
    pub kp: f64,
    /// Velocity gain (N·m·s/rad).
    pub kv: f64,
    /// Joint damping (N·m·s/rad).
    pub damping: f64,
    /// Dry friction of the joint (N·m).
    pub frictionloss: f64,
    /// Rotor inertia reflected at the joint (kg·m²).
    pub armature: f64,
}

impl Default for Servo {
    fn default() -> Servo {
        Servo {
            kp: 2000.0,
            kv: 60.0,
            damping: 2.0,
            frictionloss: 0.2,
            armature: 0.05,
        }
    }
}

impl Servo {
    /// Refuse a gain or coefficient that is negative or not finite, or a zero position gain.
    pub fn validate(&self, file: &str) -> Result<()> {
        for (field, v) in [
            ("servo.kp", self.kp),
            ("servo.kv", self.kv),
            ("servo.damping", self.damping),
            ("servo.frictionloss", self.frictionloss),
            ("servo.armature", self.armature),
        ] {
            if !(v.is_finite() && (0.0..=1e7).contains(&v)) {
                return Err(Error::Invalid(format!(
                    "{file}: {field} = {} is not in [0, 1e7]",
                    crate::io::shown(v)
                )));
            }
        }
        if self.kp == 0.0 {
            return Err(Error::Invalid(format!(
                "{file}: servo.kp = 0 holds no posture"
            )));
        }
        Ok(())
    }
}

/// Where the camera stands, in the robot's base frame (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPlacement {
    /// The camera's position.
    pub position: [f64; 3],
    /// The point it looks at.
    pub look_at: [f64; 3],
    /// Vertical field of view (deg).
    pub fovy_deg: f64,
    /// Image size (pixels).
    pub width: usize,
    /// Image size (pixels).
    pub height: usize,
}

/// What goes into the model besides the body.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The servos and joint dynamics.
    pub servo: Servo,
    /// Radius of the links' capsules (m).
    pub link_radius: f64,
    /// Radius of the markers (m).
    pub marker_radius: f64,
    /// The camera, named [`CAMERA`].
    pub camera: CameraPlacement,
    /// Height of the floor under the robot (m, base frame).
    pub floor_z: f64,
    /// Simulation time step (s).
    pub timestep: f64,
}

/// The camera's name in a written model.
pub const CAMERA: &str = "eye";

/// The name of the geom that is the marker on `point`.
pub fn marker_geom(point: &str) -> String {
    format!("marker:{point}")
}

/// The name of the servo driving `joint`.
pub fn servo_name(joint: &str) -> String {
    format!("servo:{joint}")
}

fn attr(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('"', "&quot;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn v3(v: &Vector3<f64>) -> String {
    format!("{} {} {}", v.x, v.y, v.z)
}

fn pose(iso: &Isometry3<f64>) -> String {
    let q = iso.rotation.quaternion();
    format!(
        "pos=\"{}\" quat=\"{} {} {} {}\"",
        v3(&iso.translation.vector),
        q.w,
        q.i,
        q.j,
        q.k
    )
}

/// The camera's axes in the base frame: x right and y up in the image, looking along −z
/// (MuJoCo's convention), for a camera looking at `look_at` with the base's z up.
pub fn camera_axes(c: &CameraPlacement) -> Result<[Vector3<f64>; 3]> {
    let p = Vector3::from(c.position);
    let f = Vector3::from(c.look_at) - p;
    if !(f.iter().all(|v| v.is_finite()) && f.norm() > 1e-6) {
        return Err(Error::Invalid(
            "camera.look_at must differ from camera.position".into(),
        ));
    }
    let f = f.normalize();
    let up = if f.cross(&Vector3::z()).norm() > 1e-6 {
        Vector3::z()
    } else {
        Vector3::y()
    };
    let x = f.cross(&up).normalize();
    let y = x.cross(&f);
    Ok([x, y, -f])
}

/// The camera's pose in the base frame (x right, y up, looking along −z).
pub fn camera_pose(c: &CameraPlacement) -> Result<Isometry3<f64>> {
    let [x, y, z] = camera_axes(c)?;
    let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    Ok(Isometry3::from_parts(
        nalgebra::Translation3::from(Vector3::from(c.position)),
        nalgebra::UnitQuaternion::from_rotation_matrix(&r),
    ))
}

fn xyaxes(c: &CameraPlacement) -> Result<String> {
    let [x, y, _] = camera_axes(c)?;
    Ok(format!("{} {}", v3(&x), v3(&y)))
}

/// The MJCF text of `truth` (the whole model its chain is on; the chain's joints driven, the
/// others held at home) in `scene`, with a marker on each of the chain's points (at most
/// [`PALETTE`]'s six).
pub fn write(truth: &Chain, scene: &Scene) -> Result<String> {
    let model = truth.model();
    let points: Vec<&str> = truth.point_names().collect();
    if points.len() > PALETTE.len() {
        return Err(Error::Invalid(format!(
            "{} markers asked for; a camera tells at most {} colours apart",
            points.len(),
            PALETTE.len()
        )));
    }
    let driven: Vec<usize> = truth.joint_indices().to_vec();
    let home = model.home();
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); model.joints.len() + 1];
    for (i, j) in model.joints.iter().enumerate() {
        children[j.parent.map_or(0, |p| p + 1)].push(i);
    }
    // A body's frame: the joint's origin, with its home motion folded in when it is not driven.
    let frame_of = |i: usize| {
        let j = &model.joints[i];
        if driven.contains(&i) {
            j.origin
        } else {
            j.origin * j.motion(home[i])
        }
    };
    let mut body = String::new();
    // Depth-first, each body written inside its parent.
    fn emit(
        out: &mut String,
        node: Option<usize>,
        depth: usize,
        ctx: &Ctx<'_>,
        children: &[Vec<usize>],
        frame_of: &dyn Fn(usize) -> Isometry3<f64>,
    ) -> Result<()> {
        let pad = "  ".repeat(depth);
        let kids = &children[node.map_or(0, |p| p + 1)];
        if let Some(i) = node {
            let j = &ctx.model.joints[i];
            writeln!(
                out,
                "{pad}<body name=\"{}\" {}>",
                attr(&format!("link:{}", j.name)),
                pose(&frame_of(i))
            )
            .ok();
            if ctx.driven.contains(&i) {
                let kind = if j.kind == JointKind::Prismatic {
                    "slide"
                } else {
                    "hinge"
                };
                let range = match j.limits {
                    Some(l) if j.kind != JointKind::Continuous => {
                        format!(" range=\"{} {}\" limited=\"true\"", l.min, l.max)
                    }
                    _ => " limited=\"false\"".into(),
                };
                let s = &ctx.scene.servo;
                writeln!(
                    out,
                    "{pad}  <joint name=\"{}\" type=\"{kind}\" axis=\"{}\"{range} damping=\"{}\" frictionloss=\"{}\" armature=\"{}\"/>",
                    attr(&j.name),
                    v3(&j.axis),
                    s.damping,
                    s.frictionloss,
                    s.armature
                )
                .ok();
            }
        }
        // Capsules to the child joints and to the frames this body carries. A marker shows
        // whole: capsules stop short of it, and start clear of one at the body's origin.
        let r = ctx.scene.link_radius;
        let clear = ctx.scene.marker_radius + r + 0.01;
        let marked_at = |n: Option<usize>| {
            n.is_some()
                && ctx.model.frames.iter().any(|f| {
                    f.parent == n
                        && ctx.points.contains(&f.name.as_str())
                        && f.offset.translation.vector.norm() < clear
                })
        };
        let mut ends: Vec<(Vector3<f64>, bool)> = kids
            .iter()
            .map(|&k| (frame_of(k).translation.vector, marked_at(Some(k))))
            .collect();
        for f in ctx.model.frames.iter().filter(|f| f.parent == node) {
            let marked = ctx.points.contains(&f.name.as_str());
            ends.push((f.offset.translation.vector, marked));
        }
        let from_marker = marked_at(node);
        let mut mass_given = false;
        for (end, marked) in &ends {
            let len = end.norm();
            let start = if from_marker { clear } else { 0.0 };
            let stop = if *marked { len - clear } else { len };
            if stop - start < 1e-3 || node.is_none() {
                continue;
            }
            let dir = end / len;
            writeln!(
                out,
                "{pad}  <geom type=\"capsule\" fromto=\"{} {}\" size=\"{r}\" class=\"link\"/>",
                v3(&(dir * start)),
                v3(&(dir * stop))
            )
            .ok();
            mass_given = true;
        }
        if node.is_some() && !mass_given {
            // A body with no link of its own still has mass; a marked one hides it inside
            // the marker.
            let size = if from_marker {
                ctx.scene.marker_radius * 0.9
            } else {
                r
            };
            writeln!(
                out,
                "{pad}  <geom type=\"sphere\" size=\"{size}\" class=\"link\"/>"
            )
            .ok();
        }
        for f in ctx.model.frames.iter().filter(|f| f.parent == node) {
            if let Some(k) = ctx.points.iter().position(|p| *p == f.name) {
                writeln!(
                    out,
                    "{pad}  <geom name=\"{}\" type=\"sphere\" pos=\"{}\" size=\"{}\" material=\"marker{k}\" class=\"marker\"/>",
                    attr(&marker_geom(&f.name)),
                    v3(&f.offset.translation.vector),
                    ctx.scene.marker_radius,
                )
                .ok();
            }
        }
        for &k in kids {
            emit(out, Some(k), depth + 1, ctx, children, frame_of)?;
        }
        if node.is_some() {
            writeln!(out, "{pad}</body>").ok();
        }
        Ok(())
    }
    struct Ctx<'a> {
        model: &'a crate::kinematics::Model,
        driven: &'a [usize],
        points: &'a [&'a str],
        scene: &'a Scene,
    }
    let ctx = Ctx {
        model,
        driven: &driven,
        points: &points,
        scene,
    };
    emit(&mut body, None, 2, &ctx, &children, &frame_of)?;
    let mut materials = String::new();
    for (k, c) in PALETTE.iter().enumerate() {
        writeln!(
            materials,
            "    <material name=\"marker{k}\" rgba=\"{} {} {} 1\" emission=\"1\" specular=\"0\" shininess=\"0\"/>",
            c[0] / 255,
            c[1] / 255,
            c[2] / 255
        )
        .ok();
    }
    let c = &scene.camera;
    let mut actuators = String::new();
    for &i in &driven {
        let j = &model.joints[i];
        writeln!(
            actuators,
            "    <position name=\"{}\" joint=\"{}\" kp=\"{}\" kv=\"{}\"/>",
            attr(&servo_name(&j.name)),
            attr(&j.name),
            scene.servo.kp,
            scene.servo.kv
        )
        .ok();
    }
    Ok(format!(
        r#"<mujoco model="{name}">
  <compiler angle="radian" inertiafromgeom="true" boundmass="0.01" boundinertia="1e-5"/>
  <option timestep="{dt}" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual>
    <global offwidth="{w}" offheight="{h}"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>
  <default>
    <default class="link">
      <geom rgba="0.55 0.57 0.6 1" density="1000" contype="1" conaffinity="2"/>
    </default>
    <default class="marker">
      <geom contype="0" conaffinity="0" density="50"/>
    </default>
  </default>
  <asset>
{materials}  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" diffuse="0.5 0.5 0.5" castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 {floor}" size="5 5 0.1" rgba="0.3 0.3 0.32 1" contype="2" conaffinity="1"/>
    <camera name="{cam}" pos="{cp}" xyaxes="{xy}" fovy="{fovy}"/>
{body}  </worldbody>
  <actuator>
{actuators}  </actuator>
</mujoco>
"#,
        name = attr(&model.name),
        dt = scene.timestep,
        w = c.width,
        h = c.height,
        floor = scene.floor_z,
        cam = CAMERA,
        cp = v3(&Vector3::from(c.position)),
        xy = xyaxes(c)?,
        fovy = c.fovy_deg,
    ))
}
