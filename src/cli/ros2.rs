//! `bodyschema ros2`: the body as a ROS 2 node on pure-Rust DDS (see [`bodyschema::ros2`]).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, bail};
use bodyschema::body::{Body, BodySpec, Knows, PoseTolerance};
use bodyschema::kinematics::urdf;
use bodyschema::ros2::{NodeConfig, description, domain_from_env, run, tf, zenoh};
use bodyschema::zenoh_config::zenoh_config;

use super::robot::BodyArgs;

/// The ROS 2 middleware the node speaks.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rmw {
    /// DDS, as rmw_cyclonedds and rmw_fastrtps speak it.
    Dds,
    /// rmw_zenoh's conventions over Zenoh: goals, joint states, trajectories and goal results.
    Zenoh,
}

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
    /// Broadcast the learnt frames on /tf under this prefix, beside the nominal ones.
    #[arg(long, value_name = "PREFIX", default_value = tf::DEFAULT_PREFIX)]
    pub tf_prefix: String,
    /// Broadcast no learnt frames on /tf.
    #[arg(long)]
    pub no_learnt_tf: bool,
    /// Read the robot's URDF from this topic, as robot_state_publisher publishes it (the
    /// default when no robot or --urdf is given); --base defaults to its root link, --tip is
    /// needed.
    #[arg(long, value_name = "TOPIC", num_args = 0..=1,
          default_missing_value = description::DEFAULT_TOPIC,
          conflicts_with_all = ["robot", "urdf"])]
    pub robot_description_topic: Option<String>,
    /// How long to wait for a description that loads on that topic (s).
    #[arg(long, default_value_t = 30.0, value_name = "S")]
    pub robot_description_timeout_s: f64,
    /// The ROS 2 middleware. `zenoh` speaks rmw_zenoh's key expressions, liveliness tokens and
    /// attachments, on the topics only (no action, /compute_ik, /tf or /robot_description).
    #[arg(long, value_enum, default_value = "dds")]
    pub rmw: Rmw,
    /// With --rmw zenoh: a Zenoh JSON5 configuration file (as ZENOH_SESSION_CONFIG_URI names
    /// one for rmw_zenoh); --zenoh-connect and --zenoh-listen override its endpoints.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<std::path::PathBuf>,
    /// With --rmw zenoh: endpoints to connect to (default tcp/localhost:7447, where rmw_zenoh's
    /// router, rmw_zenohd, listens).
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_connect: Vec<String>,
    /// With --rmw zenoh: endpoints to listen on, for peers to connect to.
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_listen: Vec<String>,
}

/// The Zenoh session's configuration for --rmw zenoh, refusing what rmw_zenoh's transport
/// cannot do; `None` for DDS.
fn zenoh_session(a: &Args, from_graph: bool) -> anyhow::Result<Option<::zenoh::Config>> {
    let zenoh_given =
        a.zenoh_config.is_some() || !a.zenoh_connect.is_empty() || !a.zenoh_listen.is_empty();
    if a.rmw == Rmw::Dds {
        if zenoh_given {
            bail!("--zenoh-config, --zenoh-connect and --zenoh-listen need --rmw zenoh");
        }
        return Ok(None);
    }
    if a.follow_joint_trajectory.is_some() {
        bail!(
            "--follow-joint-trajectory: with --rmw zenoh the node publishes its motions only \
             (the action runs over DDS)"
        );
    }
    if from_graph {
        bail!(
            "--rmw zenoh needs a robot or --urdf: the description on /robot_description is \
             read over DDS only"
        );
    }
    if a.loopback_only {
        bail!(
            "--loopback-only is for DDS: with --rmw zenoh, name the endpoints \
             (--zenoh-connect, --zenoh-listen)"
        );
    }
    let connect = if a.zenoh_connect.is_empty() && a.zenoh_config.is_none() {
        vec![zenoh::DEFAULT_CONNECT.to_string()]
    } else {
        a.zenoh_connect.clone()
    };
    // Multicast scouting off, as in rmw_zenoh's default session; a file keeps its own choice.
    let c = zenoh_config(
        a.zenoh_config.as_deref(),
        &a.zenoh_listen,
        &connect,
        a.zenoh_config.is_some(),
    )?;
    Ok(Some(c))
}

/// The body from a URDF read on the graph: the spec's choices, on the description's chain from
/// --base (default: its root link) to --tip.
fn body_of_description(a: &Args, text: &str, topic: &str) -> bodyschema::Result<(Body, String)> {
    let r = &a.body.robot;
    let (root, _) = urdf::root_and_leaves(text, topic)?;
    let base = r.base.clone().unwrap_or(root);
    let tips: Vec<&str> = r.tip.iter().map(String::as_str).collect();
    let model = urdf::load_str(text, topic, &base, &tips)?;
    let mut spec = BodySpec::new(None);
    spec.chain.clone_from(&r.chain);
    spec.points.clone_from(&r.points);
    spec.knows = match &a.body.schema {
        Some(f) => Knows::SchemaFile(f.clone()),
        None => Knows::Exact,
    };
    spec.pose_goals_m = a.pose_goals;
    let mut body = spec
        .builder()
        .with_model(std::sync::Arc::new(model))
        .build()?;
    body.set_pose_tolerance(PoseTolerance::mm_deg(a.tolerance_mm, a.tolerance_deg))?;
    Ok((body, base))
}

pub fn run_node(a: Args) -> anyhow::Result<()> {
    let domain_id = domain_from_env()?;
    let given = &a.body.robot;
    // No robot and no URDF: the description comes from the graph.
    let topic = match (&a.robot_description_topic, &given.robot, &given.urdf) {
        (Some(t), _, _) => Some(t.clone()),
        (None, None, None) => Some(description::DEFAULT_TOPIC.to_string()),
        _ => None,
    };
    let session = zenoh_session(&a, topic.is_some())?;
    let robot = a.body.robot();
    if robot.tip.len() > 1 {
        bail!("this command drives one tip: give one --tip LINK");
    }
    if let Some(lever) = a.pose_goals
        && !(lever.is_finite() && lever > 0.0 && lever <= 10.0)
    {
        bail!(
            "--pose-goals {}: the marker lever must be in (0, 10] m",
            bodyschema::io::shown(lever)
        );
    }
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
    let tf_prefix = if a.no_learnt_tf {
        None
    } else {
        tf::check_prefix(&a.tf_prefix)?;
        Some(a.tf_prefix.clone())
    };
    let mut cfg = NodeConfig {
        domain_id,
        name: a.name.clone(),
        frame: String::new(),
        rate_hz: a.rate_hz,
        loopback_only: a.loopback_only,
        ik_timeout: std::time::Duration::from_secs_f64(a.ik_timeout_s),
        follow_joint_trajectory: a.follow_joint_trajectory.clone(),
        action_timeout: std::time::Duration::from_secs_f64(a.action_timeout_s),
        tf_prefix,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))
        .context("installing the SIGINT/SIGTERM handler")?;
    let (body, base) = match &topic {
        Some(topic) => {
            if given.tip.is_empty() {
                bail!(
                    "the robot's description from {topic} needs --tip LINK (the effector link; \
                     --base defaults to its root link)"
                );
            }
            if a.body.schema.is_none() && !a.body.exact {
                bail!(
                    "a robot described on {topic} has no shipped schema: give --schema FILE \
                     (see `bodyschema train`) or --exact"
                );
            }
            let t = a.robot_description_timeout_s;
            if !(t.is_finite() && t > 0.0 && t <= 86_400.0) {
                bail!(
                    "--robot-description-timeout-s {}: a timeout is in (0, 86400] s",
                    bodyschema::io::shown(t)
                );
            }
            let (body, base) = description::wait_for(
                &cfg,
                topic,
                std::time::Duration::from_secs_f64(t),
                &stop,
                &mut |line| eprintln!("{line}"),
                &mut |text| body_of_description(&a, text, topic),
            )?;
            (body, Some(base))
        }
        None => {
            let mut spec = a.body.spec()?;
            spec.pose_goals_m = a.pose_goals;
            let mut body = spec.build()?;
            body.set_pose_tolerance(PoseTolerance::mm_deg(a.tolerance_mm, a.tolerance_deg))
                .context("--tolerance-mm / --tolerance-deg")?;
            (body, robot.base.clone())
        }
    };
    let named = if topic.is_some() { None } else { robot.robot };
    cfg.frame = match (&a.frame, &named, base) {
        (Some(f), _, _) => f.clone(),
        (None, None, Some(base)) => base,
        (None, Some(r), _) if r.starts_with("icub") => "root_link".into(),
        _ => "base_link".into(),
    };
    let counts = match session {
        None => run(&body, &cfg, &stop, &mut |line| eprintln!("{line}"))?,
        Some(z) => zenoh::run(&body, &cfg, z, &stop, &mut |line| eprintln!("{line}"))?,
    };
    eprintln!(
        "stopped: {} joint states, {} goals, {} trajectories published, {} messages dropped, \
         {} IK requests, {} solved, {} goal results, {} motions sent to the controller, {} \
         executed, {} learnt /tf messages",
        counts.joint_states,
        counts.goals,
        counts.trajectories,
        counts.dropped,
        counts.ik_requests,
        counts.ik_solved,
        counts.results,
        counts.executions,
        counts.executed,
        counts.tf_messages
    );
    Ok(())
}
