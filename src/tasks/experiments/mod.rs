//! The experiments behind `bodyschema report`: each takes its configuration and a progress
//! callback and returns typed results (rows, series, the runs a figure shows);
//! [`crate::report`] turns them into Markdown, CSV and SVG.
//!
//! - [`reach`]: Table 3, the whole joint range, timing; [`reach_figures`]: Figs. 5 and 7;
//! - [`schema`]: learning the schema, Tables 1–2 and Fig. 4;
//! - [`chain`]: the kinematic-chain schema on six robots;
//! - [`act`]: the alignment loop (Fig. 8), bump paths (Fig. 10), the reach planner;
//! - [`assembly`]: the kinematic fuse-box assembly over random layouts;
//! - [`two_robots`]: two TX90L in one workspace (Fig. 11);
//! - [`looks`]: fewer looks, chosen where the schema is least sure, and how sure it is;
//!   [`recovery_looks`]: recovery after a change, looks chosen against looks at random;
//! - [`real_body`]: schemas learnt from a camera's view of a perturbed body, and the tasks on it;
//! - [`pose`]: pose goals; [`pose_precision`]: pose goals at TRAC-IK's precision, beside it;
//! - [`world`]: the body in MuJoCo, changes followed there, the assembly with contact.

pub mod act;
pub mod assembly;
pub mod chain;
pub mod looks;
pub mod pose;
pub mod pose_paths;
pub mod pose_precision;
pub mod reach;
pub mod reach_figures;
pub mod real_body;
pub mod recovery_looks;
pub mod schema;
pub mod two_robots;
pub mod world;
pub mod world_looks;

/// Where an experiment reports its progress: one line at a time.
pub type Progress<'a> = &'a mut dyn FnMut(&str);
