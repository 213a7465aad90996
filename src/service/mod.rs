//! bodyschema as a networked motor-control service (Zenoh): perception, planners and the robot's
//! joint server send goals and get trajectories and predictions, across processes and machines.
//!
//! - [`protocol`]: the JSON messages, their limits and the JSON Schema;
//! - [`engine`]: the answers (reach, imagine, fk, info) and the current posture, middleware-free;
//! - `server` (feature `service`): the Zenoh session, queryables, subscriber and publisher;
//! - `bench` (feature `service`): reach queries per second and latency percentiles;
//! - `web` (feature `service`): the live 3D page and its WebSocket stream (`serve --web`).

#[cfg(feature = "service")]
pub mod bench;
pub mod engine;
pub mod protocol;
#[cfg(feature = "service")]
pub mod server;
#[cfg(feature = "service")]
pub mod web;

pub use engine::Engine;
