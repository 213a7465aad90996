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

    #[error("joint '{joint}' = {value} is not a finite number")]
    NonFinite { joint: String, value: f64 },

    #[error("joint '{joint}' = {value} {unit} is outside its limits [{min}, {max}] {unit}")]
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

    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}
