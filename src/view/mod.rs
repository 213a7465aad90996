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

mod camera;
mod check;
mod compose;
mod html;
mod links;
pub use html::{IndexEntry, index};
pub use links::{LINK_MIN_M, link_segments};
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

/// In the sample times `times` (increasing, at least one), the sample before or at `t`, the
/// next, and the fraction of the way to it, as the page reads a motion or a track.
fn locate(times: &[f64], t: f64) -> (usize, usize, f64) {
    let n = times.len();
    let i = times
        .partition_point(|&s| s <= t)
        .saturating_sub(1)
        .min(n - 1);
    let i1 = (i + 1).min(n - 1);
    let span = times[i1] - times[i];
    let f = if span > 0.0 && t > times[i] {
        ((t - times[i]) / span).min(1.0)
    } else {
        0.0
    };
    (i, i1, f)
}

impl SolidView {
    /// The displacement of its centre at time `t` (s), as the page draws it (m).
    pub fn offset_at(&self, t: f64) -> [f64; 3] {
        let Some(tr) = &self.track else {
            return [0.0; 3];
        };
        let (i, i1, f) = locate(&tr.t, t);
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
        let (i, i1, f) = locate(&tr.t, t);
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

impl View {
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
