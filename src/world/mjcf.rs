//! A body description written as a MuJoCo model (MJCF): one body per joint, capsules between the
//! joints, position servos with finite gains on the driven joints, coloured spherical markers on
//! the observed points, a camera and lights. The description given is the body's truth (a
//! [`crate::observe::real_body::RealBody`]'s deviated chain), so the simulated robot is not the
//! nominal one the schema starts from.

use std::fmt::Write;

use nalgebra::{Isometry3, Vector3};

use super::detect::PALETTE;
use crate::error::{Error, Result};
use crate::kinematics::{Chain, JointKind, Model};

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
    /// Links stop this far short of a marker's surface (m), so that the camera sees it whole.
    pub marker_clearance: f64,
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

/// One robot of a written world: its true model, the joints driven (the others held at home),
/// the points marked, and where its base stands in the world (the first robot's base frame).
#[derive(Debug, Clone)]
pub struct CellRobot<'a> {
    /// The robot as it truly is.
    pub model: &'a Model,
    /// The model's joints driven by servos (indices into its joints).
    pub driven: Vec<usize>,
    /// The model's frames that carry a marker.
    pub points: Vec<String>,
    /// Its base in the world frame.
    pub base: Isometry3<f64>,
    /// Put before each of its joint, body and marker names (empty for one robot; two copies of
    /// one description need it).
    pub prefix: String,
    /// Its markers are solid balls that touch what they meet (a pushing arm's finger), not
    /// paint that passes through.
    pub solid_markers: bool,
}

impl<'m> CellRobot<'m> {
    /// The whole model `chain` is on, standing at the origin, the chain's joints driven and a
    /// marker on each of its points.
    pub fn of_chain(chain: &'m Chain) -> CellRobot<'m> {
        CellRobot {
            model: chain.model(),
            driven: chain.joint_indices().to_vec(),
            points: chain.point_names().map(String::from).collect(),
            base: Isometry3::identity(),
            prefix: String::new(),
            solid_markers: false,
        }
    }
}

/// The fuse-box assembly's parts as bodies with collision geometry (m, world frame): a table,
/// a fuse box with a square hole in its top, and a fuse standing on the table. The fuse carries
/// a coloured knob on its top, where the gripper takes it ([`FUSE`]), and the box a coloured
/// fiducial on its top beside the hole ([`HOLE`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Parts {
    /// Height of the table's top.
    pub table_z: f64,
    /// Centre of the table's top (x, y).
    pub table_centre: [f64; 2],
    /// Edge lengths of the table's top (x, y).
    pub table_size: [f64; 2],
    /// The fuse's radius.
    pub fuse_radius: f64,
    /// The fuse's height.
    pub fuse_height: f64,
    /// The box's edge lengths (x, y, z).
    pub box_size: [f64; 3],
    /// Half the hole's side.
    pub hole_half: f64,
    /// The hole's depth from the box's top.
    pub hole_depth: f64,
    /// Where the fiducial's centre is from the hole's top centre (box frame).
    pub fiducial: [f64; 3],
    /// Where the fuse and the box stand at first (x, y); a trial moves them.
    pub fuse_at: [f64; 2],
    /// Where the box stands at first (x, y).
    pub box_at: [f64; 2],
}

impl Parts {
    /// The knob's centre in the fuse's frame (the fuse's centre).
    pub fn knob(&self, marker_radius: f64) -> [f64; 3] {
        [0.0, 0.0, 0.5 * self.fuse_height + marker_radius]
    }

    /// Refuse sizes that are not positive and finite, or a hole the fuse cannot enter.
    pub fn validate(&self, what: &str) -> Result<()> {
        let sizes = [
            ("fuse radius", self.fuse_radius),
            ("fuse height", self.fuse_height),
            ("box x", self.box_size[0]),
            ("box y", self.box_size[1]),
            ("box z", self.box_size[2]),
            ("hole", self.hole_half),
            ("hole depth", self.hole_depth),
            ("table x", self.table_size[0]),
            ("table y", self.table_size[1]),
        ];
        for (field, v) in sizes {
            if !(v.is_finite() && v > 0.0 && v < 10.0) {
                return Err(Error::Invalid(format!(
                    "{what}: the {field} ({} m) must be in (0, 10) m",
                    crate::io::shown(v)
                )));
            }
        }
        if self.hole_half <= self.fuse_radius {
            return Err(Error::Invalid(format!(
                "{what}: a hole {:.1} mm wide takes no fuse {:.1} mm wide",
                2e3 * self.hole_half,
                2e3 * self.fuse_radius
            )));
        }
        if 2.0 * self.hole_half >= self.box_size[0].min(self.box_size[1])
            || self.hole_depth >= self.box_size[2]
        {
            return Err(Error::Invalid(format!(
                "{what}: the hole must lie inside the box, with a floor under it"
            )));
        }
        Ok(())
    }
}

/// The fuse's knob and the marker colour it has, after the robots' markers.
pub const FUSE: &str = "fuse";
/// The box's fiducial beside the hole.
pub const HOLE: &str = "hole";
/// The name of the equality constraint that is the gripper (off until it closes).
pub const GRIP: &str = "grip";

/// The MJCF text of `truth` (the whole model its chain is on; the chain's joints driven, the
/// others held at home) in `scene`, with a marker on each of the chain's points (at most
/// [`PALETTE`]'s six).
pub fn write(truth: &Chain, scene: &Scene) -> Result<String> {
    write_cell(&[CellRobot::of_chain(truth)], None, scene)
}

/// The MJCF text of a cell: `robots` in one world, with the assembly's `parts` when given (the
/// gripper on the first robot's first point) in `scene`. Marker colours go in order over the
/// robots' points, then the fuse's knob and the box's fiducial.
pub fn write_cell(
    robots: &[CellRobot<'_>],
    parts: Option<&Parts>,
    scene: &Scene,
) -> Result<String> {
    let mut n_markers: usize = robots.iter().map(|r| r.points.len()).sum();
    if parts.is_some() {
        n_markers += 2;
    }
    if n_markers > PALETTE.len() {
        return Err(Error::Invalid(format!(
            "{n_markers} markers asked for; a camera tells at most {} colours apart",
            PALETTE.len()
        )));
    }
    let mut body = String::new();
    let mut actuators = String::new();
    let mut colour = 0;
    let mut hand_body = None;
    for (k, robot) in robots.iter().enumerate() {
        write_robot(&mut body, &mut actuators, robot, scene, colour)?;
        if k == 0 {
            hand_body = first_point_body(robot);
        }
        colour += robot.points.len();
    }
    let mut equality = String::new();
    if let Some(parts) = parts {
        parts.validate("the assembly's parts")?;
        let hand = hand_body.ok_or_else(|| {
            Error::Invalid("the assembly needs a point on the first robot for its gripper".into())
        })?;
        write_parts(&mut body, parts, scene, colour);
        writeln!(
            equality,
            "  <equality>\n    <connect name=\"{GRIP}\" body1=\"{}\" body2=\"{FUSE}\" anchor=\"0 0 0\" active=\"false\"/>\n  </equality>",
            attr(&hand)
        )
        .ok();
    }
    let name = robots.first().map_or("world", |r| r.model.name.as_str());
    document(
        name,
        scene,
        &Sections {
            body,
            equality,
            actuators,
        },
    )
}

/// A robot's bodies (its markers coloured from `colour0` on) into `body`, and a position servo
/// per driven joint into `actuators`.
fn write_robot(
    body: &mut String,
    actuators: &mut String,
    robot: &CellRobot<'_>,
    scene: &Scene,
    colour0: usize,
) -> Result<()> {
    let model = robot.model;
    for p in &robot.points {
        if !model.frames.iter().any(|f| &f.name == p) {
            return Err(Error::Invalid(format!(
                "robot '{}' has no frame '{p}' to put a marker on",
                model.name
            )));
        }
    }
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); model.joints.len() + 1];
    for (i, j) in model.joints.iter().enumerate() {
        children[j.parent.map_or(0, |p| p + 1)].push(i);
    }
    let ctx = Ctx {
        model,
        driven: &robot.driven,
        points: &robot.points,
        scene,
        prefix: &robot.prefix,
        colour0,
        solid_markers: robot.solid_markers,
    };
    writeln!(
        body,
        "    <body name=\"{}\" {}>",
        attr(&format!("base:{}", robot.prefix)),
        pose(&robot.base)
    )
    .ok();
    emit(body, None, 3, &ctx, &children)?;
    writeln!(body, "    </body>").ok();
    for &i in &robot.driven {
        let j = &model.joints[i];
        let name = format!("{}{}", robot.prefix, j.name);
        writeln!(
            actuators,
            "    <position name=\"{}\" joint=\"{}\" kp=\"{}\" kv=\"{}\"/>",
            attr(&servo_name(&name)),
            attr(&name),
            scene.servo.kp,
            scene.servo.kv
        )
        .ok();
    }
    Ok(())
}

/// The body that carries a robot's first point (checked to exist), where the gripper holds.
fn first_point_body(robot: &CellRobot<'_>) -> Option<String> {
    let model = robot.model;
    let p = robot.points.first()?;
    let f = model.frames.iter().find(|f| &f.name == p).expect("checked");
    Some(match f.parent {
        Some(j) => format!("link:{}{}", robot.prefix, model.joints[j].name),
        None => format!("base:{}", robot.prefix),
    })
}

/// The parts of an MJCF document that depend on the robots and parts.
struct Sections {
    body: String,
    equality: String,
    actuators: String,
}

/// Vertices a marker's mesh has: its rendered surface is their convex hull, set out to the
/// sphere's mean radius. MuJoCo's own sphere (28 slices by 16 stacks) lies up to 1 % of its
/// radius inside, seen as a centre 0.25 mm too far.
const MARKER_VERTICES: usize = 5000;

/// The markers' mesh: points spread evenly over a sphere of `radius` (a Fibonacci lattice).
fn marker_mesh(radius: f64) -> String {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let n = MARKER_VERTICES;
    // The hull's 2N near-equilateral facets (area a = 2π/N on the unit sphere) lie inside it
    // by a/(2√3) on average; set out that far, its mean radius is the sphere's.
    let radius = radius / (1.0 - std::f64::consts::PI / (3f64.sqrt() * n as f64));
    let mut vertex = String::with_capacity(n * 30);
    for i in 0..n {
        let z = 1.0 - (2 * i + 1) as f64 / n as f64;
        let ring = (1.0 - z * z).sqrt();
        let a = golden * i as f64;
        write!(
            vertex,
            "{}{:.7} {:.7} {:.7}",
            if i == 0 { "" } else { " " },
            radius * ring * a.cos(),
            radius * ring * a.sin(),
            radius * z
        )
        .ok();
    }
    format!("    <mesh name=\"marker\" vertex=\"{vertex}\"/>\n")
}

/// The whole MJCF document: compiler, options, defaults, the markers' materials, the floor,
/// light and camera, and the sections.
fn document(name: &str, scene: &Scene, s: &Sections) -> Result<String> {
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
    let marker_mesh = marker_mesh(scene.marker_radius);
    let c = &scene.camera;
    let (body, equality, actuators) = (&s.body, &s.equality, &s.actuators);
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
      <geom rgba="0.55 0.57 0.6 1" density="1000" contype="{ROBOT}" conaffinity="{robot_meets}"/>
    </default>
    <default class="marker">
      <geom type="mesh" mesh="marker" contype="0" conaffinity="0" density="50"/>
    </default>
    <default class="part">
      <geom contype="{PART}" conaffinity="{part_meets}" friction="0.6 0.005 0.0001" solref="0.004 1"/>
    </default>
  </default>
  <asset>
{materials}{marker_mesh}  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" diffuse="0.5 0.5 0.5" castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 {floor}" size="5 5 0.1" rgba="0.3 0.3 0.32 1" contype="{ENV}" conaffinity="{env_meets}"/>
    <camera name="{cam}" pos="{cp}" xyaxes="{xy}" fovy="{fovy}"/>
{body}  </worldbody>
{equality}  <actuator>
{actuators}  </actuator>
</mujoco>
"#,
        name = attr(name),
        dt = scene.timestep,
        w = c.width,
        h = c.height,
        robot_meets = ENV | PART,
        part_meets = ROBOT | ENV | PART,
        env_meets = ROBOT | PART,
        floor = scene.floor_z,
        cam = CAMERA,
        cp = v3(&Vector3::from(c.position)),
        xy = xyaxes(c)?,
        fovy = c.fovy_deg,
    ))
}

/// Contact classes: a robot's links meet the environment and the parts, not each other.
const ROBOT: u32 = 1;
const ENV: u32 = 2;
const PART: u32 = 4;

struct Ctx<'a> {
    model: &'a Model,
    driven: &'a [usize],
    points: &'a [String],
    scene: &'a Scene,
    prefix: &'a str,
    colour0: usize,
    solid_markers: bool,
}

impl Ctx<'_> {
    /// A body's frame: the joint's origin, with its home motion folded in when it is not
    /// driven.
    fn frame_of(&self, i: usize) -> Isometry3<f64> {
        let j = &self.model.joints[i];
        if self.driven.contains(&i) {
            j.origin
        } else {
            j.origin * j.motion(self.model.home()[i])
        }
    }

    fn marked(&self, name: &str) -> Option<usize> {
        self.points.iter().position(|p| p == name)
    }
}

/// Opens the body of joint `i` at its frame, with the joint itself when it is driven.
fn open_link_body(out: &mut String, pad: &str, ctx: &Ctx<'_>, i: usize) {
    let j = &ctx.model.joints[i];
    writeln!(
        out,
        "{pad}<body name=\"{}\" {}>",
        attr(&format!("link:{}{}", ctx.prefix, j.name)),
        pose(&ctx.frame_of(i))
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
            attr(&format!("{}{}", ctx.prefix, j.name)),
            v3(&j.axis),
            s.damping,
            s.frictionloss,
            s.armature
        )
        .ok();
    }
}

/// The marker spheres of the frames `node` carries, each in its own colour.
fn write_markers(out: &mut String, pad: &str, ctx: &Ctx<'_>, node: Option<usize>) {
    for f in ctx.model.frames.iter().filter(|f| f.parent == node) {
        if let Some(k) = ctx.marked(&f.name) {
            let solid = if ctx.solid_markers {
                format!(" contype=\"{ROBOT}\" conaffinity=\"{}\"", ENV | PART)
            } else {
                String::new()
            };
            writeln!(
                out,
                "{pad}  <geom name=\"{}\" pos=\"{}\" material=\"marker{}\" class=\"marker\"{solid}/>",
                attr(&marker_geom(&format!("{}{}", ctx.prefix, f.name))),
                v3(&f.offset.translation.vector),
                ctx.colour0 + k,
            )
            .ok();
        }
    }
}

/// Depth-first, each body written inside its parent.
fn emit(
    out: &mut String,
    node: Option<usize>,
    depth: usize,
    ctx: &Ctx<'_>,
    children: &[Vec<usize>],
) -> Result<()> {
    let pad = "  ".repeat(depth);
    let kids = &children[node.map_or(0, |p| p + 1)];
    if let Some(i) = node {
        open_link_body(out, &pad, ctx, i);
    }
    // Capsules to the child joints and to the frames this body carries. A marker shows whole:
    // capsules stop short of it, and start clear of one at the body's origin.
    let r = ctx.scene.link_radius;
    let clear = ctx.scene.marker_radius + r + ctx.scene.marker_clearance;
    let marked_at = |n: Option<usize>| {
        n.is_some()
            && ctx.model.frames.iter().any(|f| {
                f.parent == n
                    && ctx.marked(&f.name).is_some()
                    && f.offset.translation.vector.norm() < clear
            })
    };
    let mut ends: Vec<(Vector3<f64>, bool)> = kids
        .iter()
        .map(|&k| (ctx.frame_of(k).translation.vector, marked_at(Some(k))))
        .collect();
    for f in ctx.model.frames.iter().filter(|f| f.parent == node) {
        ends.push((f.offset.translation.vector, ctx.marked(&f.name).is_some()));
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
        // A body with no link of its own still has mass; a marked one hides it inside the
        // marker.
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
    write_markers(out, &pad, ctx, node);
    for &k in kids {
        emit(out, Some(k), depth + 1, ctx, children)?;
    }
    if node.is_some() {
        writeln!(out, "{pad}</body>").ok();
    }
    Ok(())
}

/// The table (fixed), the fuse box and the fuse (free bodies), with the knob and the fiducial
/// coloured `colour` and `colour + 1`.
fn write_parts(out: &mut String, p: &Parts, scene: &Scene, colour: usize) {
    let mr = scene.marker_radius;
    let [tx, ty] = p.table_centre;
    let [sx, sy] = p.table_size;
    let t = 0.04;
    writeln!(
        out,
        "    <geom name=\"table\" type=\"box\" pos=\"{tx} {ty} {}\" size=\"{} {} {}\" rgba=\"0.45 0.36 0.28 1\" contype=\"{ENV}\" conaffinity=\"{}\"/>",
        p.table_z - t / 2.0,
        sx / 2.0,
        sy / 2.0,
        t / 2.0,
        ROBOT | PART
    )
    .ok();
    // The box's frame: its footprint's centre on the table; the hole's walls around a square.
    let [bx, by, bz] = p.box_size;
    let (h, d, a) = (bz, p.hole_depth, p.hole_half);
    let floor = h - d;
    let wall_x = (bx / 2.0 - a) / 2.0;
    let wall_y = (by / 2.0 - a) / 2.0;
    let rgba = "rgba=\"0.62 0.6 0.52 1\"";
    writeln!(
        out,
        "    <body name=\"fuse-box\" pos=\"{} {} {}\">\n      <freejoint name=\"fuse-box\"/>",
        p.box_at[0], p.box_at[1], p.table_z
    )
    .ok();
    let mut geom = |pos: [f64; 3], half: [f64; 3]| {
        writeln!(
            out,
            "      <geom type=\"box\" pos=\"{} {} {}\" size=\"{} {} {}\" {rgba} class=\"part\" density=\"2000\"/>",
            pos[0], pos[1], pos[2], half[0], half[1], half[2]
        )
        .ok();
    };
    geom([0.0, 0.0, floor / 2.0], [bx / 2.0, by / 2.0, floor / 2.0]);
    let zw = h - d / 2.0;
    geom([a + wall_x, 0.0, zw], [wall_x, by / 2.0, d / 2.0]);
    geom([-a - wall_x, 0.0, zw], [wall_x, by / 2.0, d / 2.0]);
    geom([0.0, a + wall_y, zw], [a, wall_y, d / 2.0]);
    geom([0.0, -a - wall_y, zw], [a, wall_y, d / 2.0]);
    writeln!(
        out,
        "      <geom name=\"{}\" pos=\"{} {} {}\" material=\"marker{}\" class=\"marker\"/>\n    </body>",
        marker_geom(HOLE),
        p.fiducial[0],
        p.fiducial[1],
        h + p.fiducial[2],
        colour + 1
    )
    .ok();
    let knob = p.knob(mr);
    writeln!(
        out,
        "    <body name=\"{FUSE}\" pos=\"{} {} {}\">\n      <joint name=\"{FUSE}\" type=\"free\" damping=\"0.002\"/>\n      <geom type=\"cylinder\" size=\"{} {}\" rgba=\"0.85 0.85 0.8 1\" class=\"part\" density=\"1500\"/>\n      <geom name=\"{}\" pos=\"{} {} {}\" material=\"marker{colour}\" class=\"marker\"/>\n    </body>",
        p.fuse_at[0],
        p.fuse_at[1],
        p.table_z + p.fuse_height / 2.0,
        p.fuse_radius,
        p.fuse_height / 2.0,
        marker_geom(FUSE),
        knob[0],
        knob[1],
        knob[2],
    )
    .ok();
}
