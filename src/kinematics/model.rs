//! The immutable description of a body: a tree of moving joints with named frames.
//!
//! Fixed joints are folded into the origins of the joints and frames below them, so every
//! joint in a [`Model`] moves. Joints are stored in topological order (a parent comes before
//! its children), which makes forward kinematics a single pass over the joint list.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use super::arms::{Side, TwoArms};
use crate::error::{Error, Result};

/// How a joint moves about (or along) its axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    /// Rotation about the axis, with position limits.
    Revolute,
    /// Rotation about the axis without position limits.
    Continuous,
    /// Translation along the axis, with position limits.
    Prismatic,
}

impl JointKind {
    /// Whether the joint rotates (revolute or continuous) rather than slides.
    pub fn is_rotational(self) -> bool {
        !matches!(self, JointKind::Prismatic)
    }

    /// Unit of the joint coordinate inside the library.
    pub fn unit(self) -> &'static str {
        if self.is_rotational() { "rad" } else { "m" }
    }
}

/// Closed interval of allowed joint positions (rad or m).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Limits {
    /// Lower bound (rad or m).
    pub min: f64,
    /// Upper bound (rad or m).
    pub max: f64,
}

impl Limits {
    /// Whether `q` lies in the interval, bounds included.
    pub fn contains(&self, q: f64) -> bool {
        q >= self.min && q <= self.max
    }
    /// The interval's midpoint (rad or m).
    pub fn mid(&self) -> f64 {
        0.5 * (self.min + self.max)
    }
    /// The interval's width, `max - min` (rad or m).
    pub fn span(&self) -> f64 {
        self.max - self.min
    }
}

/// One moving joint.
#[derive(Debug, Clone)]
pub struct Joint {
    /// The joint's name, unique in the model (as the robot file or URDF names it).
    pub name: String,
    /// Parent joint (index into [`Model::joints`]); `None` means the joint hangs from the root frame.
    pub parent: Option<usize>,
    /// Pose of this joint's frame (at zero position) in its parent's moving frame.
    pub origin: Isometry3<f64>,
    /// How the joint moves: revolute, continuous or prismatic.
    pub kind: JointKind,
    /// Axis of motion, in this joint's frame.
    pub axis: Unit<Vector3<f64>>,
    /// Position limits; `None` only for continuous joints.
    pub limits: Option<Limits>,
    /// Velocity limit (rad/s or m/s) where the source gives one.
    pub velocity_limit: Option<f64>,
    /// Position the joint holds when it is not part of the chain being driven.
    pub home: f64,
    /// Where reaches start unless told otherwise (the robot file's `[start]`); `None`: the
    /// middle of the limits.
    pub start: Option<f64>,
}

impl Joint {
    /// Transform of the joint's motion by `q` (rad or m).
    #[inline]
    pub fn motion(&self, q: f64) -> Isometry3<f64> {
        match self.kind {
            JointKind::Revolute | JointKind::Continuous => Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&self.axis, q),
            ),
            JointKind::Prismatic => Isometry3::from_parts(
                Translation3::from(self.axis.into_inner() * q),
                UnitQuaternion::identity(),
            ),
        }
    }

    /// Range a joint is sampled from: its limits, or one turn for a continuous joint.
    pub fn range(&self) -> Limits {
        self.limits.unwrap_or(Limits {
            min: -std::f64::consts::PI,
            max: std::f64::consts::PI,
        })
    }
}

/// A named point/frame rigidly attached to a joint (palm, wrist, flange, tool centre point).
#[derive(Debug, Clone)]
pub struct Frame {
    /// The frame's name, unique in the model.
    pub name: String,
    /// Joint that carries the frame; `None` means the root frame.
    pub parent: Option<usize>,
    /// Pose of the frame in the parent joint's moving frame.
    pub offset: Isometry3<f64>,
}

/// A named selection of joints (the inputs) and frames (the effectors) of a model.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ChainSpec {
    /// The chain's name, unique in the model.
    pub name: String,
    /// What the chain is, in words.
    pub description: String,
    /// Names of the joints the chain drives, in input order.
    pub joints: Vec<String>,
    /// Effector points; the first is the main effector.
    pub points: Vec<String>,
}

/// The immutable description of one robot. Share it between threads behind an `Arc`.
#[derive(Debug, Clone)]
pub struct Model {
    /// The robot's name; a variant's is `robot-variant` (`icub-v2`).
    pub name: String,
    /// What the robot is, in words.
    pub description: String,
    /// Description of the root frame (where it is, which way the axes point).
    pub root_frame: String,
    /// The moving joints, each after its parent.
    pub joints: Vec<Joint>,
    /// The named frames: link frames, effector points, tool centre points, markers.
    pub frames: Vec<Frame>,
    /// The chains the description defines.
    pub chains: Vec<ChainSpec>,
    /// Two arms over a shared torso, when the description declares them (`[arms]`).
    pub arms: Option<TwoArms>,
}

impl Model {
    /// Check the invariants every algorithm relies on. Called by every loader.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Invalid(format!("robot '{}': {m}", self.name)));
        let mut seen = std::collections::HashSet::new();
        for (i, j) in self.joints.iter().enumerate() {
            if !seen.insert(j.name.as_str()) {
                return bad(format!("joint name '{}' is used twice", j.name));
            }
            if let Some(p) = j.parent
                && p >= i
            {
                return bad(format!(
                    "joint '{}' comes before its parent joint (the list must be topologically ordered)",
                    j.name
                ));
            }
            if !iso_is_finite(&j.origin) {
                return bad(format!("joint '{}' has a non-finite origin", j.name));
            }
            if !j.axis.iter().all(|v| v.is_finite()) {
                return bad(format!("joint '{}' has a non-finite axis", j.name));
            }
            match (j.kind, j.limits) {
                (JointKind::Continuous, _) => {}
                (_, None) => return bad(format!("joint '{}' needs position limits", j.name)),
                (_, Some(l)) => {
                    if !(l.min.is_finite() && l.max.is_finite() && l.min <= l.max) {
                        return bad(format!(
                            "joint '{}' has invalid limits [{}, {}]",
                            j.name, l.min, l.max
                        ));
                    }
                }
            }
            if !j.home.is_finite() {
                return bad(format!("joint '{}' has a non-finite home position", j.name));
            }
            if let Some(v) = j.start
                && !(v.is_finite() && j.limits.is_none_or(|l| l.contains(v)))
            {
                return bad(format!(
                    "joint '{}': start {v} is outside its limits {:?}",
                    j.name, j.limits
                ));
            }
        }
        let mut seen = std::collections::HashSet::new();
        for f in &self.frames {
            if !seen.insert(f.name.as_str()) {
                return bad(format!("frame name '{}' is used twice", f.name));
            }
            if !iso_is_finite(&f.offset) {
                return bad(format!("frame '{}' has a non-finite offset", f.name));
            }
        }
        let joint_names: std::collections::HashSet<&str> =
            self.joints.iter().map(|j| j.name.as_str()).collect();
        for c in &self.chains {
            if c.joints.is_empty() || c.points.is_empty() {
                return bad(format!("chain '{}' needs joints and points", c.name));
            }
            if let Some(j) = c.joints.iter().find(|j| !joint_names.contains(j.as_str())) {
                return Err(self.no_joint(j));
            }
            for p in &c.points {
                self.frame_index(p)?;
            }
        }
        Ok(())
    }

    /// Number of moving joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// This model with three markers on `frame`: frames `<frame>+x`, `+y` and `+z`, `lever_m`
    /// along its axes. A pose goal pulls them ([`crate::pmp::orientation`]); a schema learns them as it
    /// learns any point.
    pub fn with_markers(&self, frame: &str, lever_m: f64) -> Result<Model> {
        if !(lever_m.is_finite() && lever_m > 1e-3 && lever_m <= 10.0) {
            return Err(Error::Invalid(format!(
                "marker lever {lever_m} m: give a length in (0.001, 10] m"
            )));
        }
        let f = self.frames[self.frame_index(frame)?].clone();
        let mut m = self.clone();
        for (a, name) in marker_names(frame).into_iter().enumerate() {
            if self.frames.iter().any(|g| g.name == name) {
                return Err(Error::Invalid(format!(
                    "robot '{}' already has a frame '{name}'",
                    self.name
                )));
            }
            let shift = nalgebra::Translation3::from(nalgebra::Vector3::ith(a, lever_m));
            m.frames.push(Frame {
                name,
                parent: f.parent,
                offset: f.offset * shift,
            });
        }
        m.validate()?;
        Ok(m)
    }

    /// Index in [`Model::joints`] of the joint named `name`.
    pub fn joint_index(&self, name: &str) -> Result<usize> {
        self.joints
            .iter()
            .position(|j| j.name == name)
            .ok_or_else(|| self.no_joint(name))
    }

    /// The error for a joint name the model does not have, listing those it has.
    pub fn no_joint(&self, name: &str) -> Error {
        Error::Invalid(format!(
            "robot '{}' has no joint '{name}'; its joints: {}",
            self.name,
            listed(self.joints.iter().map(|j| j.name.as_str()))
        ))
    }

    /// Index in [`Model::frames`] of the frame named `name`; [`Error::UnknownFrame`] if none.
    pub fn frame_index(&self, name: &str) -> Result<usize> {
        self.frames
            .iter()
            .position(|f| f.name == name)
            .ok_or_else(|| Error::UnknownFrame {
                robot: self.name.clone(),
                frame: name.to_string(),
                known: listed(self.frames.iter().map(|f| f.name.as_str())),
            })
    }

    /// The chain named `name`; [`Error::UnknownChain`] if the model has none.
    pub fn chain_spec(&self, name: &str) -> Result<&ChainSpec> {
        self.chains
            .iter()
            .find(|c| c.name == name)
            .ok_or_else(|| Error::UnknownChain {
                robot: self.name.clone(),
                chain: name.to_string(),
                known: listed(self.chains.iter().map(|c| c.name.as_str())),
            })
    }

    /// The two arms over a shared torso the description declares (`[arms]` in a robot file).
    pub fn two_arms(&self) -> Result<&TwoArms> {
        self.arms.as_ref().ok_or_else(|| {
            Error::Invalid(format!(
                "robot '{}' declares no two arms over a torso ([arms] in its robot file); \
                 choose one of its chains",
                self.name
            ))
        })
    }

    /// The arm a frame is on: one of its points, or a frame an arm's joint moves (`None`: the
    /// torso's, the root's, or a robot without arms).
    pub fn side_of_frame(&self, frame: &str) -> Option<Side> {
        let arms = self.arms.as_ref()?;
        if let Some(s) = arms.side_of(frame) {
            return Some(s);
        }
        let parent = self.frames.iter().find(|f| f.name == frame)?.parent;
        [Side::Right, Side::Left].into_iter().find(|&s| {
            arms.arm(s).joints.iter().any(|j| {
                self.joint_index(j)
                    .is_ok_and(|i| self.is_ancestor(i, parent))
            })
        })
    }

    /// The home posture of every joint (model order).
    pub fn home(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.home).collect()
    }

    /// Is joint `ancestor` on the path from the root to joint `joint` (inclusive)?
    pub fn is_ancestor(&self, ancestor: usize, joint: Option<usize>) -> bool {
        let mut cur = joint;
        while let Some(j) = cur {
            if j == ancestor {
                return true;
            }
            cur = self.joints[j].parent;
        }
        false
    }

    /// Forward kinematics of every joint frame (after its motion) for a full posture.
    /// `poses` must have one entry per joint.
    pub fn forward_joints(&self, posture: &[f64], poses: &mut [Isometry3<f64>]) {
        debug_assert_eq!(posture.len(), self.joints.len());
        debug_assert_eq!(poses.len(), self.joints.len());
        for (i, j) in self.joints.iter().enumerate() {
            let local = j.origin * j.motion(posture[i]);
            poses[i] = match j.parent {
                Some(p) => poses[p] * local,
                None => local,
            };
        }
    }

    /// Pose of a frame in the root frame, given the joint poses of [`Model::forward_joints`].
    #[inline]
    pub fn frame_pose(&self, frame: usize, poses: &[Isometry3<f64>]) -> Isometry3<f64> {
        let f = &self.frames[frame];
        match f.parent {
            Some(p) => poses[p] * f.offset,
            None => f.offset,
        }
    }
}

fn iso_is_finite(iso: &Isometry3<f64>) -> bool {
    iso.translation.vector.iter().all(|v| v.is_finite())
        && iso.rotation.coords.iter().all(|v| v.is_finite())
}

/// The hand frame's axes, in marker order.
pub const AXES: [&str; 3] = ["x", "y", "z"];

/// The marker `axis` (0 x, 1 y, 2 z) of `point`, as [`Model::with_markers`] names it.
pub fn marker_name(point: &str, axis: usize) -> String {
    format!("{point}+{}", AXES[axis])
}

/// The three markers of `point`.
pub fn marker_names(point: &str) -> [String; 3] {
    [0, 1, 2].map(|a| marker_name(point, a))
}

/// Names as an error lists them: comma-separated.
fn listed<'a>(names: impl Iterator<Item = &'a str>) -> String {
    names.collect::<Vec<_>>().join(", ")
}
