//! Ground-truth bodies: the kinematic model of a robot, its chains and forward kinematics.

pub mod arms;
pub mod builtin;
mod chain;
pub mod clearance;
mod model;
pub mod robot_file;
pub mod urdf;
pub mod visual;

pub use arms::{Arm, Side, TwoArms};
pub use chain::{Chain, ChainWorkspace};
pub use model::{
    AXES, ChainSpec, Frame, Joint, JointKind, Limits, Model, marker_name, marker_names,
};
pub use visual::Visuals;
