//! The learnt body schema: the paper's networks and the kinematic-chain schema, their training,
//! the schema file, Jacobians from the learnt numbers.

pub mod adapt;
pub mod chain;
pub mod chain_fit;
pub mod checkpoint;
pub mod compiled;
pub mod eval;
pub mod file;
pub mod fit;
pub mod hybrid;
pub mod learn;
pub mod mirror;
pub mod mlp;
pub mod prior;
pub mod settings;
pub mod shipped;
pub mod source;
pub mod train;
pub mod uncertainty;

pub use chain::{ChainSchema, ChainSchemaWorkspace, EffectorUnit, JointUnit, UnitKind};
pub use file::{Schema, SchemaKind, SchemaMap, SchemaMeta, Training};
pub use hybrid::{HybridSchema, HybridWorkspace};
pub use mlp::{
    Activation, BatchWorkspace, JointEncoding, Layer, NetWorkspace, Network, Scaling, encoded_width,
};
