//! Acting in the world (SPEC §6): scenes, simulated perception, the perception–action loop,
//! virtual trajectories around obstacles, and imagined actions.
//!
//! - [`geometry`]: shapes and distances (point, segment, capsule);
//! - [`perception`]: seen positions with a shared bias and independent noise;
//! - [`align`]: the alignment loop (Fig. 8);
//! - [`avoid`]: bump paths chosen from the obstacles, and their execution (Fig. 10);
//! - [`known`]: the volume a schema was learnt in, where imagination trusts it;
//! - [`scene`]: scenes in TOML (table, fuse, fuse box, obstacles, perception, layouts);
//! - [`assembly`]: the fuse-box assembly as a planned, imagined, executed sequence, on the
//!   iCub ([`assembly::icub`]) or in a two-arm industrial cell ([`assembly::pair`]);
//! - [`planner`]: which means reaches a goal (an arm, the torso recruited, a stick), imagined;
//! - [`two_robots`]: two arms' anticipated links checked over time, re-planned by waiting;
//! - [`on_real_body`]: the tasks on a body that is not its description, driven by the
//!   description, a learnt schema, or that schema followed online;
//! - [`world_run`]: babble, learn, and reach open and closed loop through any
//!   [`crate::world::World`] (the kinematic world or MuJoCo);
//! - [`experiments`]: the experiments behind `bodyschema report`, returning typed results.

pub mod align;
pub mod assembly;
pub mod avoid;
pub mod experiments;
pub mod geometry;
pub mod known;
pub mod on_real_body;
pub mod perception;
pub mod planner;
pub mod scene;
pub mod two_robots;
pub mod world_run;
