//! One error type for the library: every variant names the file, field, element or value at fault.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A robot description (built-in TOML file) is malformed.
    #[error("robot file {file}: {message}")]
    RobotFile { file: String, message: String },

    /// A URDF file is malformed or uses something bodyschema does not support.
    #[error("URDF {file}: {message}")]
    Urdf { file: String, message: String },

    #[error("unknown robot '{name}'; built-in robots: {known}")]
    UnknownRobot { name: String, known: String },

    #[error("robot '{robot}' has no chain '{chain}'; its chains: {known}")]
    UnknownChain {
        robot: String,
        chain: String,
        known: String,
    },

    #[error("robot '{robot}' has no frame '{frame}'; its frames: {known}")]
    UnknownFrame {
        robot: String,
        frame: String,
        known: String,
    },

    #[error("chain '{chain}' takes {expected} joint values ({names}), got {got}")]
    JointCount {
        chain: String,
        expected: usize,
        got: usize,
        names: String,
    },

    /// A computation given a deadline ([`crate::pmp::relax::RelaxParams::deadline`]) was cut off.
    #[error("the deadline passed before the relaxation ended")]
    DeadlinePassed,

    #[error("joint '{joint}' = {value} is not a finite number")]
    NonFinite { joint: String, value: f64 },

    #[error("{}", outside_limits(joint, *value, *min, *max, unit))]
    OutsideLimits {
        joint: String,
        value: f64,
        min: f64,
        max: f64,
        unit: &'static str,
    },

    /// A buffer handed to a kinematics routine has the wrong size (a programming error of the caller).
    #[error("{what}: expected {expected}, got {got}")]
    Shape {
        what: &'static str,
        expected: String,
        got: String,
    },

    #[error("dataset {file}, line {line}: {message}")]
    Dataset {
        file: String,
        line: usize,
        message: String,
    },

    #[error("{0}")]
    Invalid(String),

    #[error("{}: {cause}", path.display())]
    Io {
        path: PathBuf,
        cause: std::io::Error,
    },
}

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
