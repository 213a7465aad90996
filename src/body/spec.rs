//! [`BodySpec`]: every choice that makes a body, as data. The command line's flags, the
//! service's `serve` options, the ROS 2 node's and the Python package's keyword arguments all
//! become one of these, and [`BodySpec::builder`] gives the one [`BodyBuilder`] that builds it.
//!
//! It reads and writes as JSON or TOML (serde), every field but the robot optional:
//!
//! ```
//! use bodyschema::body::{BodySpec, Knows};
//!
//! let spec: BodySpec = serde_json::from_str(
//!     r#"{ "robot": { "builtin": "icub" }, "chain": "right_arm_torso", "knows": "shipped" }"#,
//! )?;
//! assert_eq!(spec.knows, Knows::Shipped);
//! let body = spec.build()?;
//! assert_eq!(body.point_names(), ["r_palm"]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::{Arms, Body, BodyBuilder};
use crate::error::Result;
use crate::io::trajectory::RobotSource;

/// How a body knows itself.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Knows {
    /// By its description: the exact kinematics.
    #[default]
    Exact,
    /// By the schema shipped for this robot; refused for a robot without one.
    Shipped,
    /// By the schema shipped for this robot where one is learnt for its chain (the chain then
    /// defaults to the schema's), else by its description.
    ShippedOrExact,
    /// By a schema file (either kind).
    SchemaFile(PathBuf),
}

/// The robot's two arms over its torso (its robot file's `[arms]`), instead of a chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmsSpec {
    /// One arm or both.
    pub arms: Arms,
    /// Whether the torso moves (false freezes it in the posture).
    #[serde(default = "yes")]
    pub torso: bool,
}

/// Everything that picks a body: the robot, what of it moves and reaches, how it knows itself,
/// and where and how often its reaches start. [`BodySpec::builder`] turns it into the
/// [`BodyBuilder`], whose methods set the same fields one by one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodySpec {
    /// A built-in robot by name (`{"builtin": "icub"}`) or a URDF file with its base and tip
    /// links (`{"urdf": "arm.urdf", "base": "base_link", "tips": ["tool0"]}`), as a trajectory
    /// file names it. `None` only for a description given in memory ([`Body::of_model`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<RobotSource>,
    /// The chain to drive (default: the robot's first, or the shipped schema's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chain: Option<String>,
    /// The points it reaches with (default: a schema's points, else the chain's first, or each
    /// arm's hand). A schema body must have learnt them; an exact one gives any frame.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub points: Vec<String>,
    /// An exact body gets every point its chain names, not only the first.
    #[serde(default, skip_serializing_if = "is_false")]
    pub every_chain_point: bool,
    /// The robot's arms instead of a chain ([`BodyBuilder::arms`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arms: Option<ArmsSpec>,
    /// How it knows itself (default: exactly).
    #[serde(default)]
    pub knows: Knows,
    /// Imagined restarts tried while a goal is not reached (at most 10,000).
    #[serde(default = "ten")]
    pub restarts: usize,
    /// Seed of the restart postures.
    #[serde(default = "one")]
    pub seed: u64,
    /// Where reaches start (rad, or m for a prismatic joint; the body's joint order). Default:
    /// the start rule ([`super::start::default_start`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_rad: Option<Vec<f64>>,
    /// Pose goals on the first point: markers this far (m) along its frame's axes
    /// ([`BodyBuilder::pose_goals`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose_goals_m: Option<f64>,
}

fn yes() -> bool {
    true
}
fn ten() -> usize {
    10
}
fn one() -> u64 {
    1
}
fn is_false(b: &bool) -> bool {
    !*b
}

impl BodySpec {
    /// The defaults for `robot`: its first chain, known exactly, 10 restarts seeded 1.
    pub fn new(robot: Option<RobotSource>) -> BodySpec {
        BodySpec {
            robot,
            chain: None,
            points: Vec::new(),
            every_chain_point: false,
            arms: None,
            knows: Knows::Exact,
            restarts: 10,
            seed: 1,
            start_rad: None,
            pose_goals_m: None,
        }
    }
    /// A built-in robot (`icub`, `staubli-tx90l`, ...) with the defaults.
    pub fn builtin(name: &str) -> BodySpec {
        BodySpec::new(Some(RobotSource::Builtin {
            builtin: name.to_string(),
        }))
    }
    /// A URDF robot: one chain from link `base` to each of `tips`, with the defaults.
    pub fn urdf(path: impl Into<PathBuf>, base: &str, tips: &[&str]) -> BodySpec {
        BodySpec::new(Some(RobotSource::Urdf {
            urdf: path.into().display().to_string(),
            base: base.to_string(),
            tips: tips.iter().map(|t| t.to_string()).collect(),
        }))
    }
    /// The built-in robot's name (`None` for a URDF or a description in memory).
    pub fn builtin_name(&self) -> Option<&str> {
        match &self.robot {
            Some(RobotSource::Builtin { builtin }) => Some(builtin),
            _ => None,
        }
    }
    /// The builder of this body, to build it or to add what data cannot say (a schema or a
    /// description already in memory).
    pub fn builder(self) -> BodyBuilder {
        BodyBuilder::of_spec(self)
    }
    /// Builds the body ([`BodyBuilder::build`]).
    pub fn build(self) -> Result<Body> {
        self.builder().build()
    }
}
