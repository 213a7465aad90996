//! bodyschema as a networked motor-control service (Zenoh): perception, planners and the robot's
//! joint server send goals and get trajectories and predictions, across processes and machines.
//!
//! Built with the feature `service`.
//!
//! - [`protocol`]: the JSON messages, their limits and the JSON Schema;
//! - [`engine`]: the answers (reach, imagine, fk, info) and the current posture, middleware-free;
//! - [`server`]: the Zenoh session, queryables, subscriber and publisher;
//! - [`client`]: a client of a fleet of instances: liveliness, load spread, retries;
//! - [`versions`]: the followed schema's versions on disk;
//! - [`bench`]: reach queries per second and latency percentiles;
//! - [`web`]: the live 3D page and its WebSocket stream (`serve --web`).

pub mod bench;
pub mod client;
pub mod engine;
pub mod protocol;
pub mod server;
pub mod versions;
pub mod web;

pub use engine::Engine;
