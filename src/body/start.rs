//! Where a body's reaches start unless told otherwise: one rule for every caller (the front door,
//! the command line, the service, task files), kept beside the iCub's posture in
//! [`crate::pmp::preset`].

pub use crate::pmp::preset::default_start;

/// Whether a robot of this name is the built-in iCub (or one of its versions), whose command-line
/// defaults (the arms preset, its workspace box) differ from a chain's.
pub fn is_icub(robot: &str) -> bool {
    robot.starts_with("icub")
}
