//! bodyschema: a learnt neural body schema for robots, moved by the Passive Motion Paradigm.
//!
//! Data flows one way: a body description ([`kinematics`]) is babbled ([`babble`]) into a data set
//! from which the schema is learnt; the schema relaxes to goals; the relaxation yields trajectories.

#![warn(missing_docs)]

pub mod babble;
pub mod body;
pub mod error;
pub mod io;
pub mod kinematics;
pub mod logs;
pub mod observe;
pub mod pmp;
pub mod report;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod schema;
#[cfg(feature = "service")]
pub mod service;
pub mod tasks;
pub mod view;
pub mod world;
#[cfg(any(feature = "service", feature = "ros2"))]
pub mod zenoh_config;

pub use error::{Error, Result};
