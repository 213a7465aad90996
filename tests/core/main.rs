//! The library's integration tests in one binary (one compile and one link instead of one per
//! file): kinematics, schemas, PMP, tasks and the file formats, through the public API.

#[path = "../common/mod.rs"]
mod common;

mod act;
mod arm_pair;
mod babble;
mod body;
mod body_arms;
mod chain_schema;
mod feasible;
mod io;
mod kinematics;
mod learn;
mod logs;
mod looks;
mod observe;
mod parsers;
mod planner;
mod pmp;
mod pose;
mod pose_mlp;
mod pose_path;
mod recovery_looks;
mod ros2_ik;
mod ros2_planner;
mod ros2_tf;
mod schema;
mod shipped_schema;
mod task_file;
mod tool;
mod two_robots;
mod urdf;
mod view_page;
mod world;
#[cfg(feature = "mujoco")]
mod world_mujoco;
