//! PMP, the Passive Motion Paradigm (SPEC §3–5): goals and constraints are force fields, Jᵀ carries
//! them to the joints, the admittance distributes them, and a terminal-attractor time base brings
//! the body to equilibrium at a chosen time, with no matrix inversion.
//!
//! - [`forward_model`]: the maps relaxed through, joint space → task space (learnt schema or
//!   exact kinematics, one interface);
//! - [`network`]: motor spaces assembled per task (segments, effectors, tools; sum and assignment
//!   nodes);
//! - [`field`]: attractors and the joint-space field;
//! - [`timebase`]: the minimum-jerk and neural time base generators;
//! - [`relax`]: the integration to equilibrium;
//! - [`polish`]: the last micrometre, a damped least-squares polish of the end posture within
//!   the limits.

pub mod batch;
pub mod field;
pub mod forward_model;
pub mod network;
pub mod orientation;
pub mod path;
pub mod polish;
pub mod preset;
pub mod relax;
pub mod task_file;
pub mod timebase;
pub mod tool;

pub use field::{Attractor, Fields, JointField, RestPosture, Stiffness};
pub use forward_model::{BodyMap, LearntMap};
pub use network::{NetworkBuilder, PmpNetwork, Segment};
pub use path::{Leg, VirtualPath};
pub use relax::{Guidance, Integrator, RelaxParams, Relaxation, Summary, Trajectory, Verdict};
pub use timebase::{NeuralTbg, TimeBase};
