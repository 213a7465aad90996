//! `bodyschema ros2`: the body as a ROS 2 node on pure-Rust DDS (see [`bodyschema::ros2`]).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, bail};
use bodyschema::ros2::{NodeConfig, domain_from_env, run};
use bodyschema::schema::shipped;

use super::robot::RobotArgs;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The robot: a built-in (see `bodyschema robots`) or --urdf with --base and --tip.
    #[command(flatten)]
    pub robot: RobotArgs,
    /// Know the body by this learnt schema (safetensors).
    #[arg(long, value_name = "FILE", conflicts_with = "exact")]
    pub schema: Option<PathBuf>,
    /// Know the body by its description (default for robots with no shipped schema: required).
    #[arg(long)]
    pub exact: bool,
    /// Take /bodyschema/pose_goal: markers this far (m) along the hand's axes.
    #[arg(long, value_name = "LEVER_M", num_args = 0..=1, default_missing_value = "0.1")]
    pub pose_goals: Option<f64>,
    /// The robot's root frame that goals are in (default: the URDF's --base link, root_link
    /// for the iCub, base_link otherwise). Goals with an empty frame_id are taken as in it.
    #[arg(long, value_name = "FRAME")]
    pub frame: Option<String>,
    /// Trajectory samples per second of motion.
    #[arg(long, default_value_t = 100.0)]
    pub rate_hz: f64,
    /// The node's name.
    #[arg(long, default_value = "bodyschema")]
    pub name: String,
    /// DDS on 127.0.0.1 only (no multicast on any network interface).
    #[arg(long)]
    pub loopback_only: bool,
}

pub fn run_node(a: Args) -> anyhow::Result<()> {
    let domain_id = domain_from_env()?;
    let mut robot = a.robot.clone();
    if robot.robot.is_none() && robot.urdf.is_none() {
        robot.robot = Some("icub".into());
    }
    let mut b = robot.body_builder()?;
    b = match (&a.schema, a.exact) {
        (Some(f), _) => b.schema_file(f),
        (None, true) => b.exact(),
        (None, false) => match robot.robot.as_deref().and_then(shipped::default_for) {
            Some(_) => b.shipped(),
            None => bail!(
                "this robot has no shipped schema: give --schema FILE (see `bodyschema train`) \
                 or --exact"
            ),
        },
    };
    if let Some(lever) = a.pose_goals {
        if !(lever.is_finite() && lever > 0.0 && lever <= 10.0) {
            bail!(
                "--pose-goals {}: the marker lever must be in (0, 10] m",
                bodyschema::io::shown(lever)
            );
        }
        b = b.pose_goals(lever);
    }
    let body = b.build()?;
    let frame = match (&a.frame, &robot.robot, &robot.base) {
        (Some(f), _, _) => f.clone(),
        (None, None, Some(base)) => base.clone(),
        (None, Some(r), _) if r.starts_with("icub") => "root_link".into(),
        _ => "base_link".into(),
    };
    let cfg = NodeConfig {
        domain_id,
        name: a.name.clone(),
        frame,
        rate_hz: a.rate_hz,
        loopback_only: a.loopback_only,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))
        .context("installing the SIGINT/SIGTERM handler")?;
    let counts = run(&body, &cfg, &stop, &mut |line| eprintln!("{line}"))?;
    eprintln!(
        "stopped: {} joint states, {} goals, {} trajectories published, {} messages dropped",
        counts.joint_states, counts.goals, counts.trajectories, counts.dropped
    );
    Ok(())
}
