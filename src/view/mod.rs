//! See the body: one self-contained HTML page that draws robots in 3D, their motions over time,
//! goals, the hand's true and predicted paths, trusted volumes, obstacles and closest approaches.
//!
//! A [`View`] is a scene description in SI units (m, rad, s), built from the library's own types
//! and written by [`View::write_html`]. The page embeds three.js (vendored from npm, see
//! `src/view/vendor/`), the viewer script and the scene as JSON, so it opens offline. The page
//! carries the robots' descriptions and joint motions, and does the forward kinematics itself.
//! A robot is drawn as capsules along its links, or by its URDF visuals (meshes and primitives,
//! [`View::add_robot_visuals`]) where it has them.
//!
//! ```
//! use bodyschema::kinematics::builtin;
//! use bodyschema::view::View;
//!
//! let model = builtin::load("staubli-tx90l")?;
//! let mut view = View::new("TX90L at home");
//! let arm = view.add_robot(&model, nalgebra::Isometry3::identity(), &["tcp"])?;
//! view.add_motion(arm, "executed", &[0, 1], &[0.0, 1.0], &[0.0, 0.0, 0.5, -0.3])?;
//! view.add_goal("goal", [0.8, 0.2, 0.6], None);
//! let html = view.to_html()?;
//! assert!(html.contains("bodyschema-view/1"));
//! # Ok::<(), bodyschema::Error>(())
//! ```

mod html;
pub use html::{IndexEntry, index};
pub mod assembly;
pub mod reach;
pub mod two_robots;
mod visuals;
pub mod world;
pub use visuals::{GeometryView, MESH_BYTES_LIMIT, MeshAsset, VisualView};

use std::path::Path;

use nalgebra::{Isometry3, Point3, Quaternion, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::kinematics::{JointKind, Model};
use crate::tasks::geometry::Shape;

/// The format tag of the scene a page embeds.
pub const FORMAT: &str = "bodyschema-view/1";

/// Most samples one motion or path may carry: a page stays a page (about 40 MB of JSON at most).
pub const MAX_SAMPLES: usize = 200_000;

/// A pose as the page reads it: position (m) then the quaternion `x, y, z, w`.
pub type Pose = [f64; 7];

fn pose_of(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.coords; // i, j, k, w
    [t.x, t.y, t.z, q.x, q.y, q.z, q.w]
}

/// Index of a robot in its [`View`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RobotId(pub usize);

/// One joint of a drawn robot, as in [`crate::kinematics::Joint`].
#[derive(Debug, Clone, Serialize)]
pub struct JointView {
    /// The joint's name.
    pub name: String,
    /// Parent joint (index into the robot's joints); `None`: the robot's base.
    pub parent: Option<usize>,
    /// The joint frame at zero position, in its parent's moving frame.
    pub origin: Pose,
    /// `revolute`, `continuous` or `prismatic`.
    pub kind: JointKind,
    /// Axis of motion in the joint's frame.
    pub axis: [f64; 3],
    /// The position held where no motion drives the joint (rad or m).
    pub home: f64,
}

/// A named frame of a drawn robot that ends a link (palm, flange, tool centre point).
#[derive(Debug, Clone, Serialize)]
pub struct FrameView {
    /// The frame's name.
    pub name: String,
    /// The joint carrying it; `None`: the base.
    pub parent: Option<usize>,
    /// Its pose in the parent joint's moving frame.
    pub offset: Pose,
}

/// A robot: its description, where its base stands, and how its links are drawn.
#[derive(Debug, Clone, Serialize)]
pub struct RobotView {
    /// The robot's name.
    pub name: String,
    /// World ← base.
    pub base: Pose,
    /// Moving joints, parents first.
    pub joints: Vec<JointView>,
    /// Frames that end links.
    pub frames: Vec<FrameView>,
    /// Radius of the capsules drawn along the links (m).
    pub link_radius: f64,
    /// Visual elements (URDF `<visual>`), set by [`View::add_robot_visuals`]; empty: capsules.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub visuals: Vec<VisualView>,
    /// The joints (`None`: the base) whose links are drawn by their visuals, not as capsules.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub drawn_by_visuals: Vec<Option<usize>>,
    /// CSS colour of its solid copy; `None`: the viewer's grey.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub colour: Option<String>,
    /// Opacity of its solid copy, in (0, 1]; `None`: opaque.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub opacity: Option<f64>,
}

/// Joint positions of one robot over time.
#[derive(Debug, Clone, Serialize)]
pub struct MotionView {
    /// The robot that moves.
    pub robot: usize,
    /// Which copy of the robot moves: `executed` is drawn solid; any other layer (`imagined`,
    /// `first plan`) is a translucent copy with its own switch.
    pub layer: String,
    /// The robot's joints it drives (indices into the robot's joints), in the order of `q`.
    pub joints: Vec<usize>,
    /// Sample times (s), increasing.
    pub t: Vec<f64>,
    /// `joints.len()` positions per sample (rad or m).
    pub q: Vec<f64>,
}

/// A point moving over time: the hand's true path, the schema's prediction of it.
#[derive(Debug, Clone, Serialize)]
pub struct PathView {
    /// What it is, for the legend.
    pub label: String,
    /// CSS colour.
    pub colour: String,
    /// Dashed (a prediction) or solid.
    pub dashed: bool,
    /// Sample times (s), increasing.
    pub t: Vec<f64>,
    /// `x, y, z` per sample (m).
    pub points: Vec<f64>,
}

/// Points moving over time with links between them, drawn as thin capsules over everything
/// else: a body known only by where its parts are (a simulator's joints and markers).
#[derive(Debug, Clone, Serialize)]
pub struct SkeletonView {
    /// What it is, for the legend.
    pub label: String,
    /// CSS colour.
    pub colour: String,
    /// Radius of the links drawn (m); the points are balls twice as wide.
    pub radius: f64,
    /// Sample times (s), not decreasing.
    pub t: Vec<f64>,
    /// Points per sample.
    pub n_points: usize,
    /// `x, y, z` of each point per sample (m), sample after sample.
    pub points: Vec<f64>,
    /// Pairs of point indices joined by a link.
    pub links: Vec<[usize; 2]>,
}

/// A goal: a point, and the hand axis it asks for where it asks for one.
#[derive(Debug, Clone, Serialize)]
pub struct GoalView {
    /// What it is, for the legend.
    pub label: String,
    /// Where (m).
    pub position: [f64; 3],
    /// The direction a hand axis should point, unit, where the goal has one.
    pub axis: Option<[f64; 3]>,
}

/// An axis-aligned box drawn as edges and a faint fill: a trusted or learnt volume.
#[derive(Debug, Clone, Serialize)]
pub struct VolumeView {
    /// What it is, for the legend.
    pub label: String,
    /// Lower corner (m).
    pub min: [f64; 3],
    /// Upper corner (m).
    pub max: [f64; 3],
}

/// What a solid object is.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Solid {
    /// An axis-aligned box.
    Box {
        /// Centre (m).
        center: [f64; 3],
        /// Edge lengths (m).
        size: [f64; 3],
    },
    /// A sphere.
    Sphere {
        /// Centre (m).
        center: [f64; 3],
        /// Radius (m).
        radius: f64,
    },
    /// An upright cylinder.
    Cylinder {
        /// Centre of the bottom face (m).
        base: [f64; 3],
        /// Radius (m).
        radius: f64,
        /// Height (m).
        height: f64,
    },
}

/// A solid object of the scene: an obstacle, the fuse, the fuse box and its hole.
#[derive(Debug, Clone, Serialize)]
pub struct SolidView {
    /// What it is, for the legend.
    pub label: String,
    /// CSS colour.
    pub colour: String,
    /// The shape.
    pub solid: Solid,
    /// How it moves; `None`: it stands still.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub track: Option<SolidTrack>,
}

/// A solid's motion: turned by `rotation` about its [centre](Solid::centre), then moved by
/// `offset`, each linear (the turn spherical) between samples, held at the first before them
/// and at the last after them.
#[derive(Debug, Clone, Serialize)]
pub struct SolidTrack {
    /// Sample times (s), not decreasing.
    pub t: Vec<f64>,
    /// The displacement of its centre at each sample (m), `[x, y, z]` after one another.
    pub offset: Vec<f64>,
    /// Its turn at each sample, a unit quaternion `[x, y, z, w]` after one another, each on the
    /// same side as the one before (so that the page turns it the short way); `None`: it keeps
    /// its orientation.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotation: Option<Vec<f64>>,
}

impl Solid {
    /// One of the tasks' shapes (mm), in m.
    pub fn from_shape(shape: &Shape) -> Solid {
        let m = |v: [f64; 3]| [v[0] * 1e-3, v[1] * 1e-3, v[2] * 1e-3];
        match *shape {
            Shape::Box { center_mm, size_mm } => Solid::Box {
                center: m(center_mm),
                size: m(size_mm),
            },
            Shape::Sphere {
                center_mm,
                radius_mm,
            } => Solid::Sphere {
                center: m(center_mm),
                radius: radius_mm * 1e-3,
            },
            Shape::Cylinder {
                base_mm,
                radius_mm,
                height_mm,
            } => Solid::Cylinder {
                base: m(base_mm),
                radius: radius_mm * 1e-3,
                height: height_mm * 1e-3,
            },
        }
    }

    /// The point its position is given by: a box's or sphere's centre, a cylinder's base (m).
    pub fn reference(&self) -> [f64; 3] {
        match *self {
            Solid::Box { center, .. } | Solid::Sphere { center, .. } => center,
            Solid::Cylinder { base, .. } => base,
        }
    }

    /// Its centre, which it turns about (m): a box's or sphere's centre, half way up a
    /// cylinder.
    pub fn centre(&self) -> [f64; 3] {
        match *self {
            Solid::Box { center, .. } | Solid::Sphere { center, .. } => center,
            Solid::Cylinder { base, height, .. } => [base[0], base[1], base[2] + 0.5 * height],
        }
    }

    /// Its axis-aligned bounds (m).
    fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        match *self {
            Solid::Box { center: c, size: s } => (
                [c[0] - s[0] / 2.0, c[1] - s[1] / 2.0, c[2] - s[2] / 2.0],
                [c[0] + s[0] / 2.0, c[1] + s[1] / 2.0, c[2] + s[2] / 2.0],
            ),
            Solid::Sphere {
                center: c,
                radius: r,
            } => (
                [c[0] - r, c[1] - r, c[2] - r],
                [c[0] + r, c[1] + r, c[2] + r],
            ),
            Solid::Cylinder {
                base: b,
                radius: r,
                height: h,
            } => ([b[0] - r, b[1] - r, b[2]], [b[0] + r, b[1] + r, b[2] + h]),
        }
    }
}

impl SolidView {
    /// The sample before or at `t` and the fraction of the way to the next, as the page reads
    /// its track.
    fn locate(tr: &SolidTrack, t: f64) -> (usize, usize, f64) {
        let n = tr.t.len();
        let i =
            tr.t.partition_point(|&s| s <= t)
                .saturating_sub(1)
                .min(n - 1);
        let i1 = (i + 1).min(n - 1);
        let span = tr.t[i1] - tr.t[i];
        let f = if span > 0.0 && t > tr.t[i] {
            ((t - tr.t[i]) / span).min(1.0)
        } else {
            0.0
        };
        (i, i1, f)
    }

    /// The displacement of its centre at time `t` (s), as the page draws it (m).
    pub fn offset_at(&self, t: f64) -> [f64; 3] {
        let Some(tr) = &self.track else {
            return [0.0; 3];
        };
        let (i, i1, f) = Self::locate(tr, t);
        let o = &tr.offset;
        std::array::from_fn(|k| o[3 * i + k] + f * (o[3 * i1 + k] - o[3 * i + k]))
    }

    /// Its turn about its centre at time `t` (s), as the page draws it: spherical between
    /// samples.
    pub fn rotation_at(&self, t: f64) -> UnitQuaternion<f64> {
        let Some((tr, r)) = self
            .track
            .as_ref()
            .and_then(|tr| tr.rotation.as_ref().map(|r| (tr, r)))
        else {
            return UnitQuaternion::identity();
        };
        let (i, i1, f) = Self::locate(tr, t);
        let q = |k: usize| {
            UnitQuaternion::from_quaternion(Quaternion::new(
                r[4 * k + 3],
                r[4 * k],
                r[4 * k + 1],
                r[4 * k + 2],
            ))
        };
        let (a, b) = (q(i), q(i1));
        if f == 0.0 {
            return a;
        }
        // Samples lie on the same side, so this is the short way, as three.js's slerp takes.
        a.try_slerp(&b, f, 1e-12).unwrap_or(b)
    }

    /// Where its centre is at time `t` (s), m.
    pub fn centre_at(&self, t: f64) -> [f64; 3] {
        let (c, o) = (self.solid.centre(), self.offset_at(t));
        [c[0] + o[0], c[1] + o[1], c[2] + o[2]]
    }

    /// Where its [reference point](Solid::reference) is at time `t` (s), m: turned about the
    /// centre with it.
    pub fn position_at(&self, t: f64) -> [f64; 3] {
        let (r, c) = (self.solid.reference(), self.solid.centre());
        let arm = self.rotation_at(t) * Vector3::new(r[0] - c[0], r[1] - c[1], r[2] - c[2]);
        let at = self.centre_at(t);
        [at[0] + arm.x, at[1] + arm.y, at[2] + arm.z]
    }
}

/// The closest approach of two bodies, as anticipated or as it happened.
#[derive(Debug, Clone, Serialize)]
pub struct ApproachView {
    /// What it is, for the legend.
    pub label: String,
    /// The closest point on the first body (m).
    pub a: [f64; 3],
    /// The closest point on the second body (m).
    pub b: [f64; 3],
    /// The distance between the two surfaces (m).
    pub distance: f64,
    /// When it happens (s).
    pub t: f64,
}

/// A page that follows a service: the robot moves with what arrives on its WebSocket.
#[derive(Debug, Clone, Serialize)]
pub struct Live {
    /// The robot that follows (index into the view's robots).
    pub robot: usize,
    /// The socket's path on the page's own host (`/ws`).
    pub path: String,
    /// The joints of a message without names, in order (the service's `info.joints`).
    pub joints: Vec<String>,
    /// Their positions until the first message (rad or m).
    pub initial: Vec<f64>,
}

/// Where the page's camera starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Camera {
    /// Eye position (m).
    pub eye: [f64; 3],
    /// The point looked at (m).
    pub target: [f64; 3],
    /// The up direction.
    pub up: [f64; 3],
    /// Vertical field of view (deg).
    pub fov_deg: f64,
}

/// A scene to draw: build it with the `add_*` methods, then write it as a page.
#[derive(Debug, Clone, Serialize)]
pub struct View {
    /// [`FORMAT`].
    pub format: &'static str,
    /// The page's title.
    pub title: String,
    /// Lines of text shown under the title (what ran, what came of it).
    pub notes: Vec<String>,
    /// The robots.
    pub robots: Vec<RobotView>,
    /// Their motions.
    pub motions: Vec<MotionView>,
    /// Points moving over time.
    pub paths: Vec<PathView>,
    /// Goals.
    pub goals: Vec<GoalView>,
    /// Volumes.
    pub volumes: Vec<VolumeView>,
    /// Solid objects.
    pub solids: Vec<SolidView>,
    /// Closest approaches.
    pub approaches: Vec<ApproachView>,
    /// Bodies drawn from where their parts are.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub skeletons: Vec<SkeletonView>,
    /// The starting camera; `None`: framed on everything drawn.
    pub camera: Option<Camera>,
    /// The scene's up direction (the robots' root frames are z-up).
    pub up: [f64; 3],
    /// Set for a page that follows a service (`serve --web`).
    pub live: Option<Live>,
    /// Mesh files the robots' visuals draw, each once.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub meshes: Vec<MeshAsset>,
}

/// To a millionth (µm, µrad): the page carries no more than a screen can show, in about half
/// the characters of a full f64.
fn round6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

fn finite3(v: &[f64; 3], what: &str) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Error::Invalid(format!("view: {what} {v:?} is not finite")))
    }
}

fn check_times(t: &[f64], what: &str) -> Result<()> {
    if t.is_empty() {
        return Err(Error::Invalid(format!("view: {what} has no samples")));
    }
    if t.len() > MAX_SAMPLES {
        return Err(Error::Invalid(format!(
            "view: {what} has {} samples, more than a page takes ({MAX_SAMPLES})",
            t.len()
        )));
    }
    if let Some(i) = t.iter().position(|v| !v.is_finite()) {
        return Err(Error::Invalid(format!(
            "view: {what}: time {} at sample {i} is not finite",
            t[i]
        )));
    }
    for (i, w) in t.windows(2).enumerate() {
        if w[1] < w[0] {
            return Err(Error::Invalid(format!(
                "view: {what}: time {} at sample {} does not follow {} (times must increase)",
                w[1],
                i + 1,
                w[0]
            )));
        }
    }
    Ok(())
}

fn no_robot(i: usize, n: usize) -> Error {
    Error::Invalid(format!("view: robot {i}, but the view has {n} robots"))
}

fn check_goal(g: &GoalView) -> Result<()> {
    finite3(&g.position, &format!("goal '{}' position", g.label))?;
    if let Some(a) = &g.axis {
        finite3(a, &format!("goal '{}' axis", g.label))?;
        if a.iter().all(|v| *v == 0.0) {
            return Err(Error::Invalid(format!(
                "view: goal '{}' axis {a:?} is zero",
                g.label
            )));
        }
    }
    Ok(())
}

fn check_volume(v: &VolumeView) -> Result<()> {
    finite3(&v.min, &format!("volume '{}' min", v.label))?;
    finite3(&v.max, &format!("volume '{}' max", v.label))?;
    if let Some(k) = (0..3).find(|&k| v.min[k] > v.max[k]) {
        return Err(Error::Invalid(format!(
            "view: volume '{}': min {:?} is above max {:?} along {}",
            v.label,
            v.min,
            v.max,
            ["x", "y", "z"][k]
        )));
    }
    Ok(())
}

fn check_solid(label: &str, s: &Solid) -> Result<()> {
    let what = |f: &str| format!("solid '{label}' {f}");
    let positive = |v: f64, f: &str| {
        if v > 0.0 && v.is_finite() {
            Ok(())
        } else {
            Err(Error::Invalid(format!(
                "view: solid '{label}': {f} {v} is not above zero (and finite)"
            )))
        }
    };
    match *s {
        Solid::Box { center, size } => {
            finite3(&center, &what("centre"))?;
            for v in size {
                positive(v, &format!("size {size:?}: edge"))?;
            }
        }
        Solid::Sphere { center, radius } => {
            finite3(&center, &what("centre"))?;
            positive(radius, "radius")?;
        }
        Solid::Cylinder {
            base,
            radius,
            height,
        } => {
            finite3(&base, &what("base"))?;
            positive(radius, "radius")?;
            positive(height, "height")?;
        }
    }
    Ok(())
}

fn check_track(label: &str, tr: &SolidTrack) -> Result<()> {
    let what = format!("solid '{label}'");
    check_times(&tr.t, &what)?;
    if tr.offset.len() != 3 * tr.t.len() || tr.offset.iter().any(|v| !v.is_finite()) {
        return Err(Error::Invalid(format!(
            "view: {what}: {} offset coordinates for {} times (all finite)",
            tr.offset.len(),
            tr.t.len()
        )));
    }
    if let Some(r) = &tr.rotation
        && (r.len() != 4 * tr.t.len()
            || r.iter().any(|v| !v.is_finite())
            || r.chunks_exact(4)
                .any(|q| q.iter().map(|v| v * v).sum::<f64>() < 0.25))
    {
        return Err(Error::Invalid(format!(
            "view: {what}: {} rotation numbers for {} times (unit quaternions, finite)",
            r.len(),
            tr.t.len()
        )));
    }
    Ok(())
}

fn check_skeleton(s: &SkeletonView) -> Result<()> {
    let points = &s.points;
    let what = format!("skeleton '{}'", s.label);
    check_times(&s.t, &what)?;
    if !(s.radius > 0.0 && s.radius < 1.0) {
        return Err(Error::Invalid(format!(
            "view: {what}: radius {} m is not in (0, 1)",
            s.radius
        )));
    }
    if s.n_points == 0 || points.len() != 3 * s.n_points * s.t.len() {
        return Err(Error::Invalid(format!(
            "view: {what}: {} coordinates for {} samples of {} points (at least one)",
            points.len(),
            s.t.len(),
            s.n_points
        )));
    }
    if let Some(i) = points.iter().position(|v| !v.is_finite()) {
        return Err(Error::Invalid(format!(
            "view: {what}: coordinate {} of sample {} is not finite",
            i % (3 * s.n_points),
            i / (3 * s.n_points)
        )));
    }
    if let Some(l) = s.links.iter().find(|l| l.iter().any(|&p| p >= s.n_points)) {
        return Err(Error::Invalid(format!(
            "view: {what}: link {l:?}, but it has {} points",
            s.n_points
        )));
    }
    Ok(())
}

/// An approach's numbers, and its time within `timeline` where the page has one.
fn check_approach(x: &ApproachView, timeline: Option<(f64, f64)>) -> Result<()> {
    let label = &x.label;
    finite3(&x.a, &format!("approach '{label}' point a"))?;
    finite3(&x.b, &format!("approach '{label}' point b"))?;
    if !x.distance.is_finite() {
        return Err(Error::Invalid(format!(
            "view: approach '{label}': distance {} m is not finite",
            x.distance
        )));
    }
    if !x.t.is_finite() {
        return Err(Error::Invalid(format!(
            "view: approach '{label}': time {} s is not finite",
            x.t
        )));
    }
    if let Some((t0, t1)) = timeline {
        // A margin for times summed in another order than the timeline's.
        let eps = 1e-9 * (1.0 + t0.abs().max(t1.abs()));
        if x.t < t0 - eps || x.t > t1 + eps {
            return Err(Error::Invalid(format!(
                "view: approach '{label}': time {} s is outside the timeline [{t0}, {t1}] s",
                x.t
            )));
        }
    }
    Ok(())
}

impl View {
    /// An empty scene titled `title`.
    pub fn new(title: &str) -> View {
        View {
            format: FORMAT,
            title: title.to_string(),
            notes: Vec::new(),
            robots: Vec::new(),
            motions: Vec::new(),
            paths: Vec::new(),
            goals: Vec::new(),
            volumes: Vec::new(),
            solids: Vec::new(),
            approaches: Vec::new(),
            skeletons: Vec::new(),
            camera: None,
            up: [0.0, 0.0, 1.0],
            live: None,
            meshes: Vec::new(),
        }
    }

    /// Adds a line of text under the title.
    pub fn note(&mut self, line: impl Into<String>) {
        self.notes.push(line.into());
    }

    /// Adds a robot standing at `base` (world ← base). Its links run from joint to joint and
    /// from a joint to each frame it carries; `points` names effector frames (palm, tool centre
    /// point) that must be drawn, which are refused if the robot has no such frame.
    pub fn add_robot(
        &mut self,
        model: &Model,
        base: Isometry3<f64>,
        points: &[&str],
    ) -> Result<RobotId> {
        for p in points {
            model.frame_index(p)?;
        }
        let base_pose = pose_of(&base);
        if !base_pose.iter().all(|v| v.is_finite()) {
            return Err(Error::Invalid(format!(
                "view: robot {}: base pose {base_pose:?} is not finite",
                model.name
            )));
        }
        let joints: Vec<JointView> = model
            .joints
            .iter()
            .map(|j| JointView {
                name: j.name.clone(),
                parent: j.parent,
                origin: pose_of(&j.origin),
                kind: j.kind,
                axis: [j.axis.x, j.axis.y, j.axis.z],
                home: j.home,
            })
            .collect();
        // Frames that end a link: away from their joint and not already a joint's position.
        let frames: Vec<FrameView> = model
            .frames
            .iter()
            .filter(|f| {
                points.contains(&f.name.as_str()) || f.offset.translation.vector.norm() > 1e-3
            })
            .filter(|f| f.parent.is_some())
            .map(|f| FrameView {
                name: f.name.clone(),
                parent: f.parent,
                offset: pose_of(&f.offset),
            })
            .collect();
        // Links about an eighth of the robot's longest link thick, within 1-6 cm.
        let longest = model
            .joints
            .iter()
            .map(|j| j.origin.translation.vector.norm())
            .chain(
                model
                    .frames
                    .iter()
                    .map(|f| f.offset.translation.vector.norm()),
            )
            .fold(0.0, f64::max);
        let link_radius = (longest / 8.0).clamp(0.01, 0.06);
        self.robots.push(RobotView {
            name: model.name.clone(),
            base: base_pose,
            joints,
            frames,
            link_radius,
            visuals: Vec::new(),
            drawn_by_visuals: Vec::new(),
            colour: None,
            opacity: None,
        });
        Ok(RobotId(self.robots.len() - 1))
    }

    /// Draws a robot's solid copy in `colour` (CSS) at `opacity` (in (0, 1]), to tell it from
    /// other robots in the same place.
    pub fn set_robot_colour(&mut self, robot: RobotId, colour: &str, opacity: f64) -> Result<()> {
        if !(opacity > 0.0 && opacity <= 1.0) {
            return Err(Error::Invalid(format!(
                "view: opacity {opacity} is not in (0, 1]"
            )));
        }
        let r = self.robot_mut(robot)?;
        r.colour = Some(colour.to_string());
        r.opacity = Some(opacity);
        Ok(())
    }

    /// Sets the radius of a robot's drawn links (m).
    pub fn set_link_radius(&mut self, robot: RobotId, radius_m: f64) -> Result<()> {
        if !(radius_m > 0.0 && radius_m < 1.0) {
            return Err(Error::Invalid(format!(
                "view: link radius {radius_m} m is not in (0, 1)"
            )));
        }
        self.robot_mut(robot)?.link_radius = radius_m;
        Ok(())
    }

    fn robot_mut(&mut self, robot: RobotId) -> Result<&mut RobotView> {
        let n = self.robots.len();
        self.robots
            .get_mut(robot.0)
            .ok_or_else(|| no_robot(robot.0, n))
    }

    /// Adds a motion of `robot`: postures `q` (`joints.len()` per sample, rad or m) at times `t`
    /// (s) for the robot's joints `joints` (model indices). `layer` names the copy of the robot
    /// that moves (`executed` is the solid one).
    pub fn add_motion(
        &mut self,
        robot: RobotId,
        layer: &str,
        joints: &[usize],
        t: &[f64],
        q: &[f64],
    ) -> Result<()> {
        let r = self
            .robots
            .get(robot.0)
            .ok_or_else(|| no_robot(robot.0, self.robots.len()))?;
        let what = format!("motion '{layer}' of {}", r.name);
        check_times(t, &what)?;
        if let Some(&j) = joints.iter().find(|&&j| j >= r.joints.len()) {
            return Err(Error::Invalid(format!(
                "view: {what}: joint {j}, but the robot has {} joints",
                r.joints.len()
            )));
        }
        if q.len() != t.len() * joints.len() {
            return Err(Error::Invalid(format!(
                "view: {what}: {} positions for {} samples of {} joints",
                q.len(),
                t.len(),
                joints.len()
            )));
        }
        if let Some(i) = q.iter().position(|v| !v.is_finite()) {
            return Err(Error::Invalid(format!(
                "view: {what}: position {} of sample {} is not finite",
                i % joints.len().max(1),
                i / joints.len().max(1)
            )));
        }
        self.motions.push(MotionView {
            robot: robot.0,
            layer: layer.to_string(),
            joints: joints.to_vec(),
            t: t.to_vec(),
            q: q.iter().map(|v| round6(*v)).collect(),
        });
        Ok(())
    }

    /// Adds a moving point: `points` (m, one `[x, y, z]` per sample) at times `t` (s).
    pub fn add_path(
        &mut self,
        label: &str,
        colour: &str,
        dashed: bool,
        t: &[f64],
        points: &[[f64; 3]],
    ) -> Result<()> {
        check_times(t, &format!("path '{label}'"))?;
        if points.len() != t.len() {
            return Err(Error::Invalid(format!(
                "view: path '{label}': {} points for {} times",
                points.len(),
                t.len()
            )));
        }
        for p in points {
            finite3(p, &format!("path '{label}' point"))?;
        }
        self.paths.push(PathView {
            label: label.to_string(),
            colour: colour.to_string(),
            dashed,
            t: t.to_vec(),
            points: points.iter().flatten().map(|v| round6(*v)).collect(),
        });
        Ok(())
    }

    /// Adds a skeleton (its points are rounded as the page carries them, after the checks).
    pub fn add_skeleton(&mut self, mut s: SkeletonView) -> Result<()> {
        check_skeleton(&s)?;
        for v in &mut s.points {
            *v = round6(*v);
        }
        self.skeletons.push(s);
        Ok(())
    }

    /// Adds a goal at `position` (m), with the direction a hand axis should point where the goal
    /// asks for one (normalised here). It returns nothing, so that callers can add goals as
    /// statements; a non-finite position or a zero or non-finite axis is refused when the page
    /// is made ([`View::validate`]).
    pub fn add_goal(&mut self, label: &str, position: [f64; 3], axis: Option<[f64; 3]>) {
        let axis = axis.map(|a| {
            let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            if n > 0.0 && n.is_finite() {
                [a[0] / n, a[1] / n, a[2] / n]
            } else {
                a
            }
        });
        self.goals.push(GoalView {
            label: label.to_string(),
            position,
            axis,
        });
    }

    /// Adds an axis-aligned volume `min..max` (m); non-finite corners, or a `min` above `max`,
    /// are refused.
    pub fn add_volume(&mut self, label: &str, min: [f64; 3], max: [f64; 3]) -> Result<()> {
        let v = VolumeView {
            label: label.to_string(),
            min,
            max,
        };
        check_volume(&v)?;
        self.volumes.push(v);
        Ok(())
    }

    /// Adds a solid object; non-finite numbers and sizes not above zero are refused.
    pub fn add_solid(&mut self, label: &str, colour: &str, solid: Solid) -> Result<()> {
        check_solid(label, &solid)?;
        self.solids.push(SolidView {
            label: label.to_string(),
            colour: colour.to_string(),
            solid,
            track: None,
        });
        Ok(())
    }

    /// Adds a solid that moves: at time `t[i]` (s) it is displaced by `offsets[i]` (m) from
    /// where `solid` places it, in between linearly, before and after held at the ends.
    pub fn add_solid_track(
        &mut self,
        label: &str,
        colour: &str,
        solid: Solid,
        t: &[f64],
        offsets: &[[f64; 3]],
    ) -> Result<()> {
        self.add_solid_motion(label, colour, solid, t, offsets, None)
    }

    /// Adds a solid that moves and turns: at time `t[i]` (s) it is turned by `rotations[i]`
    /// about its [centre](Solid::centre) and its centre moved by `offsets[i]` (m) from where
    /// `solid` places it; in between linearly (the turn spherically, the short way), before and
    /// after held at the ends. `rotations: None` keeps its orientation.
    pub fn add_solid_motion(
        &mut self,
        label: &str,
        colour: &str,
        solid: Solid,
        t: &[f64],
        offsets: &[[f64; 3]],
        rotations: Option<&[UnitQuaternion<f64>]>,
    ) -> Result<()> {
        check_times(t, &format!("solid '{label}'"))?;
        if offsets.len() != t.len() {
            return Err(Error::Invalid(format!(
                "view: solid '{label}': {} offsets for {} times",
                offsets.len(),
                t.len()
            )));
        }
        for o in offsets {
            finite3(o, &format!("solid '{label}' offset"))?;
        }
        check_solid(label, &solid)?;
        let rotation = match rotations {
            None => None,
            Some(r) => {
                if r.len() != t.len() {
                    return Err(Error::Invalid(format!(
                        "view: solid '{label}': {} rotations for {} times",
                        r.len(),
                        t.len()
                    )));
                }
                let mut out: Vec<f64> = Vec::with_capacity(4 * r.len());
                let mut last: Option<Quaternion<f64>> = None;
                for (i, q) in r.iter().enumerate() {
                    let mut c = *q.quaternion();
                    if !c.coords.iter().all(|v| v.is_finite()) {
                        return Err(Error::Invalid(format!(
                            "view: solid '{label}': rotation {:?} at sample {i} is not finite",
                            c.coords.as_slice()
                        )));
                    }
                    if last.is_some_and(|l| l.dot(&c) < 0.0) {
                        c = -c;
                    }
                    last = Some(c);
                    out.extend([c.i, c.j, c.k, c.w].map(round6));
                }
                Some(out)
            }
        };
        self.solids.push(SolidView {
            label: label.to_string(),
            colour: colour.to_string(),
            solid,
            track: Some(SolidTrack {
                t: t.to_vec(),
                offset: offsets.iter().flatten().map(|v| round6(*v)).collect(),
                rotation,
            }),
        });
        Ok(())
    }

    /// Adds one of the tasks' shapes (mm) as a solid. It returns nothing, so that callers can
    /// add shapes as statements; bad numbers are refused when the page is made
    /// ([`View::validate`]).
    pub fn add_shape(&mut self, label: &str, colour: &str, shape: &Shape) {
        self.solids.push(SolidView {
            label: label.to_string(),
            colour: colour.to_string(),
            solid: Solid::from_shape(shape),
            track: None,
        });
    }

    /// Makes the page follow a service: `robot` takes the positions of `joints` (by name) from
    /// each message on the WebSocket at `path` of the page's host, starting at `initial`.
    pub fn follow(
        &mut self,
        robot: RobotId,
        path: &str,
        joints: &[String],
        initial: &[f64],
    ) -> Result<()> {
        let r = self
            .robots
            .get(robot.0)
            .ok_or_else(|| no_robot(robot.0, self.robots.len()))?;
        if let Some(j) = joints
            .iter()
            .find(|j| !r.joints.iter().any(|x| &x.name == *j))
        {
            return Err(Error::Invalid(format!(
                "view: live joint '{j}' is not a joint of {}",
                r.name
            )));
        }
        if initial.len() != joints.len() || initial.iter().any(|v| !v.is_finite()) {
            return Err(Error::Invalid(format!(
                "view: {} live initial positions for {} joints (all finite)",
                initial.len(),
                joints.len()
            )));
        }
        self.live = Some(Live {
            robot: robot.0,
            path: path.to_string(),
            joints: joints.to_vec(),
            initial: initial.to_vec(),
        });
        Ok(())
    }

    /// Marks a closest approach between `a` and `b` (m), `distance` apart (m; below zero: into
    /// each other), at time `t` (s). Non-finite numbers are refused here; a time outside the
    /// page's timeline (its motions, paths and moving solids) when the page is made, since the
    /// timeline may still grow ([`View::validate`]).
    pub fn add_approach(
        &mut self,
        label: &str,
        a: [f64; 3],
        b: [f64; 3],
        distance: f64,
        t: f64,
    ) -> Result<()> {
        let x = ApproachView {
            label: label.to_string(),
            a,
            b,
            distance,
            t,
        };
        check_approach(&x, None)?;
        self.approaches.push(x);
        Ok(())
    }

    /// The first and last time of the motions, paths and moving solids; `None`: the page has no
    /// timeline.
    pub fn timeline(&self) -> Option<(f64, f64)> {
        let spans = self
            .motions
            .iter()
            .map(|m| &m.t)
            .chain(self.paths.iter().map(|p| &p.t))
            .chain(self.skeletons.iter().map(|s| &s.t))
            .chain(
                self.solids
                    .iter()
                    .filter_map(|s| s.track.as_ref().map(|tr| &tr.t)),
            )
            .filter(|t| !t.is_empty());
        spans.fold(None, |acc, t| {
            let (a, b) = (t[0], t[t.len() - 1]);
            Some(acc.map_or((a, b), |(lo, hi): (f64, f64)| (lo.min(a), hi.max(b))))
        })
    }

    /// Checks everything the page will draw, as the `add_*` methods do and more (the fields are
    /// public, and some checks need the whole scene): robots, joints and layers named by
    /// motions and the live link exist; every number is finite; sizes are above zero; volumes'
    /// corners are in order; goals' axes are not zero; approaches happen within the timeline.
    /// [`View::to_json`] (and so every page written) calls it first.
    pub fn validate(&self) -> Result<()> {
        let n = self.robots.len();
        for r in &self.robots {
            if !r.base.iter().all(|v| v.is_finite()) {
                return Err(Error::Invalid(format!(
                    "view: robot {}: base pose {:?} is not finite",
                    r.name, r.base
                )));
            }
            if let Some(o) = r.opacity
                && !(o > 0.0 && o <= 1.0)
            {
                return Err(Error::Invalid(format!(
                    "view: robot {}: opacity {o} is not in (0, 1]",
                    r.name
                )));
            }
        }
        for m in &self.motions {
            let r = self
                .robots
                .get(m.robot)
                .ok_or_else(|| no_robot(m.robot, n))?;
            let what = format!("motion '{}' of {}", m.layer, r.name);
            check_times(&m.t, &what)?;
            if m.joints.iter().any(|&j| j >= r.joints.len())
                || m.q.len() != m.t.len() * m.joints.len()
                || m.q.iter().any(|v| !v.is_finite())
            {
                return Err(Error::Invalid(format!(
                    "view: {what}: its joints or positions do not fit the robot's {} joints",
                    r.joints.len()
                )));
            }
        }
        for p in &self.paths {
            check_times(&p.t, &format!("path '{}'", p.label))?;
            if p.points.len() != 3 * p.t.len() || p.points.iter().any(|v| !v.is_finite()) {
                return Err(Error::Invalid(format!(
                    "view: path '{}': {} coordinates for {} times (all finite)",
                    p.label,
                    p.points.len(),
                    p.t.len()
                )));
            }
        }
        for g in &self.goals {
            check_goal(g)?;
        }
        for v in &self.volumes {
            check_volume(v)?;
        }
        for s in &self.skeletons {
            check_skeleton(s)?;
        }
        for s in &self.solids {
            check_solid(&s.label, &s.solid)?;
            if let Some(tr) = &s.track {
                check_track(&s.label, tr)?;
            }
        }
        let timeline = self.timeline();
        for a in &self.approaches {
            check_approach(a, timeline)?;
        }
        if let Some(l) = &self.live
            && l.robot >= n
        {
            return Err(no_robot(l.robot, n));
        }
        Ok(())
    }

    /// The camera the page starts with: the one set, or one that frames everything drawn.
    pub fn camera(&self) -> Camera {
        if let Some(c) = self.camera {
            return c;
        }
        let pts = self.extent_points();
        let (lo, hi) = pts.iter().fold(
            ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
            |(mut lo, mut hi), p| {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
                (lo, hi)
            },
        );
        let (target, radius) = if pts.is_empty() {
            ([0.0; 3], 1.0)
        } else {
            let c = [
                0.5 * (lo[0] + hi[0]),
                0.5 * (lo[1] + hi[1]),
                0.5 * (lo[2] + hi[2]),
            ];
            let r = pts
                .iter()
                .map(|p| {
                    ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt()
                })
                .fold(0.05, f64::max);
            (c, r)
        };
        let fov_deg: f64 = 45.0;
        let d = 1.1 * radius / (0.5 * fov_deg.to_radians()).sin();
        // From the side the robots work on (their bases towards the goals and paths), turned 35
        // degrees, looking down 25 degrees.
        let centroid = |ps: &[[f64; 3]]| {
            let n = ps.len().max(1) as f64;
            ps.iter().fold([0.0; 3], |a, p| {
                [a[0] + p[0] / n, a[1] + p[1] / n, a[2] + p[2] / n]
            })
        };
        let bases: Vec<[f64; 3]> = self
            .robots
            .iter()
            .map(|r| [r.base[0], r.base[1], r.base[2]])
            .collect();
        let mut work: Vec<[f64; 3]> = self.goals.iter().map(|g| g.position).collect();
        for p in &self.paths {
            work.extend(p.points.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        }
        let front = if bases.is_empty() || work.is_empty() {
            0.0
        } else {
            let (b, w) = (centroid(&bases), centroid(&work));
            if (w[0] - b[0]).hypot(w[1] - b[1]) > 1e-3 {
                (w[1] - b[1]).atan2(w[0] - b[0])
            } else {
                0.0
            }
        };
        let (az, el) = (front + 35f64.to_radians(), 25f64.to_radians());
        let dir = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
        Camera {
            eye: [
                target[0] + d * dir[0],
                target[1] + d * dir[1],
                target[2] + d * dir[2],
            ],
            target,
            up: self.up,
            fov_deg,
        }
    }

    /// Points the camera must see: link ends at every sample of every motion, paths, goals,
    /// volumes, solids (along their tracks) and closest approaches.
    fn extent_points(&self) -> Vec<[f64; 3]> {
        let mut pts = Vec::new();
        for (ri, r) in self.robots.iter().enumerate() {
            let mut posture: Vec<f64> = r.joints.iter().map(|j| j.home).collect();
            let motions: Vec<&MotionView> = self.motions.iter().filter(|m| m.robot == ri).collect();
            let mut add = |posture: &[f64]| {
                for (a, b) in segments(r, posture, false) {
                    pts.push(a);
                    pts.push(b);
                }
            };
            if motions.is_empty() {
                add(&posture);
            }
            for m in motions {
                let n = m.t.len();
                let stride = (n / 20).max(1);
                for s in (0..n).step_by(stride).chain(std::iter::once(n - 1)) {
                    for (k, &j) in m.joints.iter().enumerate() {
                        posture[j] = m.q[s * m.joints.len() + k];
                    }
                    add(&posture);
                }
            }
        }
        for p in &self.paths {
            pts.extend(p.points.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        }
        for s in &self.skeletons {
            let per = 3 * s.n_points;
            for i in thin_indices(s.t.len(), 20) {
                pts.extend(
                    s.points[i * per..(i + 1) * per]
                        .chunks_exact(3)
                        .map(|c| [c[0], c[1], c[2]]),
                );
            }
        }
        pts.extend(self.goals.iter().map(|g| g.position));
        for a in &self.approaches {
            pts.push(a.a);
            pts.push(a.b);
        }
        for v in &self.volumes {
            pts.push(v.min);
            pts.push(v.max);
        }
        for s in &self.solids {
            let (mut lo, mut hi) = s.solid.bounds();
            if s.track.as_ref().is_some_and(|tr| tr.rotation.is_some()) {
                // Turned, it stays within the sphere about its centre through its corners.
                let c = s.solid.centre();
                let r = (0..3)
                    .map(|k| (hi[k] - c[k]).max(c[k] - lo[k]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                lo = [c[0] - r, c[1] - r, c[2] - r];
                hi = [c[0] + r, c[1] + r, c[2] + r];
            }
            let offsets: Vec<[f64; 3]> = match &s.track {
                None => vec![[0.0; 3]],
                Some(tr) => thin_indices(tr.t.len(), 20)
                    .map(|i| [tr.offset[3 * i], tr.offset[3 * i + 1], tr.offset[3 * i + 2]])
                    .collect(),
            };
            for o in offsets {
                pts.push([lo[0] + o[0], lo[1] + o[1], lo[2] + o[2]]);
                pts.push([hi[0] + o[0], hi[1] + o[1], hi[2] + o[2]]);
            }
        }
        pts
    }

    /// The scene as the page embeds it (JSON), after [`View::validate`].
    pub fn to_json(&self) -> Result<String> {
        self.validate()?;
        let mut v = serde_json::to_value(self)
            .map_err(|e| Error::Invalid(format!("view: cannot encode the scene: {e}")))?;
        v["camera"] = serde_json::to_value(self.camera())
            .map_err(|e| Error::Invalid(format!("view: cannot encode the camera: {e}")))?;
        serde_json::to_string(&v).map_err(|e| Error::Invalid(format!("view: {e}")))
    }

    /// The self-contained page.
    pub fn to_html(&self) -> Result<String> {
        Ok(html::page(&self.title, &self.to_json()?))
    }

    /// Writes the page to `path` atomically.
    pub fn write_html(&self, path: &Path) -> Result<()> {
        crate::io::write_atomic(path, self.to_html()?.as_bytes())
    }
}

/// The segments a robot's links are drawn along at a full posture (world, m): from each joint's
/// parent (or the base) to the joint, and from a joint to each frame that ends a link, except
/// where the links are [drawn by their visuals](RobotView::drawn_by_visuals). The page draws a
/// capsule along each in three.js; tests compare its pixels with these.
pub fn link_segments(robot: &RobotView, posture: &[f64]) -> Vec<([f64; 3], [f64; 3])> {
    segments(robot, posture, true)
}

/// The links' segments; `drawn`: only those drawn as capsules.
fn segments(robot: &RobotView, posture: &[f64], drawn: bool) -> Vec<([f64; 3], [f64; 3])> {
    let capsule = |carrier: Option<usize>| !drawn || !robot.drawn_by_visuals.contains(&carrier);
    let iso = |p: &Pose| {
        Isometry3::from_parts(
            nalgebra::Translation3::new(p[0], p[1], p[2]),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                p[6], p[3], p[4], p[5],
            )),
        )
    };
    let base = iso(&robot.base);
    let mut poses: Vec<Isometry3<f64>> = Vec::with_capacity(robot.joints.len());
    let mut out = Vec::new();
    let mut push = |a: Point3<f64>, b: Point3<f64>| {
        if (b - a).norm() > LINK_MIN_M {
            out.push((to3(a), to3(b)));
        }
    };
    for (i, j) in robot.joints.iter().enumerate() {
        let axis = nalgebra::Unit::new_normalize(nalgebra::Vector3::from(j.axis));
        let q = posture[i];
        let motion = match j.kind {
            JointKind::Prismatic => Isometry3::from_parts(
                nalgebra::Translation3::from(axis.into_inner() * q),
                nalgebra::UnitQuaternion::identity(),
            ),
            _ => Isometry3::from_parts(
                nalgebra::Translation3::identity(),
                nalgebra::UnitQuaternion::from_axis_angle(&axis, q),
            ),
        };
        let parent = j.parent.map_or(base, |p| poses[p]);
        let at_rest = parent * iso(&j.origin);
        if capsule(j.parent) {
            push(parent * Point3::origin(), at_rest * Point3::origin());
        }
        poses.push(at_rest * motion);
    }
    for f in robot.frames.iter().filter(|f| capsule(f.parent)) {
        let parent = f.parent.map_or(base, |p| poses[p]);
        push(
            parent * Point3::origin(),
            parent * iso(&f.offset) * Point3::origin(),
        );
    }
    out
}

/// About `most` of `0..n`, evenly spread, always with the last.
fn thin_indices(n: usize, most: usize) -> impl Iterator<Item = usize> {
    let stride = (n / most.max(1)).max(1);
    (0..n)
        .step_by(stride)
        .chain((n > 0 && !(n - 1).is_multiple_of(stride)).then(|| n - 1))
}

/// Links shorter than this are not drawn (m).
pub const LINK_MIN_M: f64 = 1e-4;

fn to3(p: Point3<f64>) -> [f64; 3] {
    [p.x, p.y, p.z]
}
