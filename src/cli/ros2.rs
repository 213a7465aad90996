//! `bodyschema ros2`: the body as a ROS 2 node on pure-Rust DDS (see [`bodyschema::ros2`]).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, bail};
use bodyschema::body::PoseTolerance;
use bodyschema::ros2::{NodeConfig, domain_from_env, run};

use super::robot::BodyArgs;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub body: BodyArgs,
    /// Take /bodyschema/pose_goal: markers this far (m) along the hand's axes.
    #[arg(long, value_name = "LEVER_M", num_args = 0..=1, default_missing_value = "0.1")]
    pub pose_goals: Option<f64>,
    /// A pose goal's hand within this of its position (mm; default 0.01 mm, TRAC-IK's 1e-5 m).
    #[arg(long, requires = "pose_goals")]
    pub tolerance_mm: Option<f64>,
    /// A pose goal's hand within this of its orientation (deg; default 1e-5 rad, TRAC-IK's).
    #[arg(long, requires = "pose_goals")]
    pub tolerance_deg: Option<f64>,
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
    /// How long an IK request on /compute_ik may take when its own timeout is zero (s).
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub ik_timeout_s: f64,
    /// Execute each motion: send it as a control_msgs/action/FollowJointTrajectory goal to
    /// this action (ros2_control's joint_trajectory_controller serves
    /// /<controller>/follow_joint_trajectory). Motions are still published on
    /// /bodyschema/joint_trajectory.
    #[arg(long, value_name = "ACTION")]
    pub follow_joint_trajectory: Option<String>,
    /// How long the action server may take to accept a goal, and to give its result after the
    /// trajectory's end (s).
    #[arg(
        long,
        default_value_t = 2.0,
        value_name = "S",
        requires = "follow_joint_trajectory"
    )]
    pub action_timeout_s: f64,
    /// DDS on 127.0.0.1 only (no multicast on any network interface).
    #[arg(long)]
    pub loopback_only: bool,
}

pub fn run_node(a: Args) -> anyhow::Result<()> {
    let domain_id = domain_from_env()?;
    let robot = a.body.robot();
    if robot.tip.len() > 1 {
        bail!("this command drives one tip: give one --tip LINK");
    }
    let mut spec = a.body.spec()?;
    if let Some(lever) = a.pose_goals {
        if !(lever.is_finite() && lever > 0.0 && lever <= 10.0) {
            bail!(
                "--pose-goals {}: the marker lever must be in (0, 10] m",
                bodyschema::io::shown(lever)
            );
        }
        spec.pose_goals_m = Some(lever);
    }
    let mut body = spec.build()?;
    body.set_pose_tolerance(PoseTolerance::mm_deg(a.tolerance_mm, a.tolerance_deg))
        .context("--tolerance-mm / --tolerance-deg")?;
    let frame = match (&a.frame, &robot.robot, &robot.base) {
        (Some(f), _, _) => f.clone(),
        (None, None, Some(base)) => base.clone(),
        (None, Some(r), _) if r.starts_with("icub") => "root_link".into(),
        _ => "base_link".into(),
    };
    if !(a.ik_timeout_s.is_finite() && a.ik_timeout_s > 0.0 && a.ik_timeout_s <= 3600.0) {
        bail!(
            "--ik-timeout-s {}: a timeout is in (0, 3600] s",
            bodyschema::io::shown(a.ik_timeout_s)
        );
    }
    if !(a.action_timeout_s.is_finite() && a.action_timeout_s > 0.0 && a.action_timeout_s <= 3600.0)
    {
        bail!(
            "--action-timeout-s {}: a timeout is in (0, 3600] s",
            bodyschema::io::shown(a.action_timeout_s)
        );
    }
    if let Some(action) = &a.follow_joint_trajectory {
        bodyschema::ros2::action::action_name(action)?;
    }
    let cfg = NodeConfig {
        domain_id,
        name: a.name.clone(),
        frame,
        rate_hz: a.rate_hz,
        loopback_only: a.loopback_only,
        ik_timeout: std::time::Duration::from_secs_f64(a.ik_timeout_s),
        follow_joint_trajectory: a.follow_joint_trajectory.clone(),
        action_timeout: std::time::Duration::from_secs_f64(a.action_timeout_s),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))
        .context("installing the SIGINT/SIGTERM handler")?;
    let counts = run(&body, &cfg, &stop, &mut |line| eprintln!("{line}"))?;
    eprintln!(
        "stopped: {} joint states, {} goals, {} trajectories published, {} messages dropped, \
         {} IK requests, {} solved, {} goal results, {} motions sent to the controller, {} \
         executed",
        counts.joint_states,
        counts.goals,
        counts.trajectories,
        counts.dropped,
        counts.ik_requests,
        counts.ik_solved,
        counts.results,
        counts.executions,
        counts.executed
    );
    Ok(())
}
