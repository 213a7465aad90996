//! One error type for the library: every variant names the file, field, element or value at fault.

use std::path::PathBuf;

/// The library's error: what went wrong, naming the file, field, element or value at fault.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A robot description (built-in TOML file) is malformed.
    #[error("robot file {file}: {message}")]
    RobotFile {
        /// The robot file's name (`robots/icub.toml`).
        file: String,
        /// What is wrong, and where in the file (segment, row, field).
        message: String,
    },

    /// A URDF file is malformed or uses something bodyschema does not support.
    #[error("URDF {file}: {message}")]
    Urdf {
        /// The URDF file's path, or the name given for URDF text.
        file: String,
        /// What is wrong, naming the link, joint or element at fault.
        message: String,
    },

    /// A built-in robot was asked for by a name no built-in robot answers to.
    #[error("unknown robot '{name}'; built-in robots: {known}")]
    UnknownRobot {
        /// The name asked for.
        name: String,
        /// Every name a built-in robot answers to, comma-separated.
        known: String,
    },

    /// A chain was asked for by a name the robot's description does not define.
    #[error("robot '{robot}' has no chain '{chain}'; its chains: {known}")]
    UnknownChain {
        /// The robot's name.
        robot: String,
        /// The chain asked for.
        chain: String,
        /// The robot's chains, comma-separated.
        known: String,
    },

    /// A frame or effector point was asked for by a name the robot does not have.
    #[error("robot '{robot}' has no frame '{frame}'; its frames: {known}")]
    UnknownFrame {
        /// The robot's name.
        robot: String,
        /// The frame asked for.
        frame: String,
        /// The robot's frames, comma-separated.
        known: String,
    },

    /// A joint vector's length differs from the chain's number of joints.
    #[error("chain '{chain}' takes {expected} joint values ({names}), got {got}")]
    JointCount {
        /// The chain's name.
        chain: String,
        /// Joint values the chain takes (its degrees of freedom).
        expected: usize,
        /// Joint values given.
        got: usize,
        /// The chain's joint names in input order, comma-separated.
        names: String,
    },

    /// A computation given a deadline ([`crate::pmp::relax::RelaxParams::deadline`]) was cut off.
    #[error("the deadline passed before the relaxation ended")]
    DeadlinePassed,

    /// A joint value is NaN or infinite.
    #[error("joint '{joint}' = {value} is not a finite number")]
    NonFinite {
        /// The joint's name.
        joint: String,
        /// The value given.
        value: f64,
    },

    /// A joint value lies outside its joint's position limits.
    #[error("{}", outside_limits(joint, *value, *min, *max, unit))]
    OutsideLimits {
        /// The joint's name.
        joint: String,
        /// The value given, in `unit`.
        value: f64,
        /// The joint's lower limit, in `unit`.
        min: f64,
        /// The joint's upper limit, in `unit`.
        max: f64,
        /// `rad` for a rotational joint (the message adds degrees), `m` for a prismatic one.
        unit: &'static str,
    },

    /// A buffer handed to a kinematics routine has the wrong size (a programming error of the caller).
    #[error("{what}: expected {expected}, got {got}")]
    Shape {
        /// The buffer at fault (`positions buffer`, `Jacobian matrix`, ...).
        what: &'static str,
        /// The size it must have.
        expected: String,
        /// The size it has.
        got: String,
    },

    /// A babbled data set (CSV) or its metadata sidecar is malformed.
    #[error("dataset {file}, line {line}: {message}")]
    Dataset {
        /// The data set's or the sidecar's path.
        file: String,
        /// The line at fault, counted from 1.
        line: usize,
        /// What is wrong on that line.
        message: String,
    },

    /// A value, setting or request is refused; the message names it and what is accepted.
    #[error("{0}")]
    Invalid(String),

    /// A world (a MuJoCo model, its camera, its markers) refused to load or to run; the message
    /// passes on MuJoCo's own where it has one.
    #[error("world {file}: {message}")]
    World {
        /// The world file or model at fault.
        file: String,
        /// What is wrong.
        message: String,
    },

    /// Reading or writing a file failed.
    #[error("{}: {cause}", path.display())]
    Io {
        /// The file read or written.
        path: PathBuf,
        /// The operating system's error.
        cause: std::io::Error,
    },
}

/// The library's result: `Result<T, Error>` unless another error type is named.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub(crate) fn io(path: impl Into<PathBuf>, cause: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            cause,
        }
    }
}

fn outside_limits(joint: &str, value: f64, min: f64, max: f64, unit: &str) -> String {
    if unit == "rad" {
        format!(
            "joint '{joint}' = {value} rad ({:.3} deg) is outside its limits [{:.3}, {:.3}] deg",
            value.to_degrees(),
            min.to_degrees(),
            max.to_degrees()
        )
    } else {
        format!("joint '{joint}' = {value} {unit} is outside its limits [{min}, {max}] {unit}")
    }
}
