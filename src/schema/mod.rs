//! The learnt body schema: networks, training, the schema file, Jacobians from the weights.

pub mod checkpoint;
pub mod compiled;
pub mod eval;
pub mod file;
pub mod fit;
pub mod mirror;
pub mod network;
pub mod shipped;
pub mod train;

pub use file::{Schema, SchemaMeta};
pub use network::{Activation, BatchWorkspace, Layer, NetWorkspace, Network, Scaling};
