//! A ROS 2 node on pure-Rust DDS (ros2-client on RustDDS): no ROS installation to build or run.
//!
//! It follows `/joint_states` (sensor_msgs/JointState), takes goals on `/bodyschema/goal`
//! (geometry_msgs/PointStamped, m, the robot's root frame) and `/bodyschema/pose_goal`
//! (geometry_msgs/PoseStamped, for a body built with pose goals), and answers each goal it can
//! reach with the motion on `/bodyschema/joint_trajectory` (trajectory_msgs/JointTrajectory),
//! from the last joint state. It serves MoveIt's IK call, moveit_msgs/srv/GetPositionIK, at
//! `/compute_ik` ([`ik`]). Every goal gets an answer on `/bodyschema/goal_result` ([`result`]);
//! with an action named, each motion is executed through ros2_control's FollowJointTrajectory
//! ([`action`]). Each joint state it takes sends the body model's learnt frames on `/tf` under a
//! prefix ([`tf`]). The body may come from the URDF on `/robot_description` ([`description`]).
//! Every other topic uses ROS 2's default QoS: reliable, volatile, keep
//! last 10. A bad message is logged with its field and dropped; the node keeps running. Those
//! lines are throttled per topic and field ([`crate::logs::Throttle`]) and echo at most
//! [`crate::logs::PEER_ECHO_BYTES`] of a message's text, so a flood cannot fill a disk.
//!
//! [`Planner`] turns messages into trajectories and IK answers and holds no DDS state, so it is tested alone;
//! [`run`] is the DDS loop around it.

pub mod action;
pub mod description;
pub mod ik;
pub mod msg;
pub mod result;
pub mod tf;
pub mod type_hash;
pub mod zenoh;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration as StdDuration, Instant};

use ros2_client::builtin_interfaces::Duration;
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, NodeName, NodeOptions, QosProfile,
    ServiceMapping, ServiceTypeName,
};

use crate::body::{Body, Motion, Orientation, PoseGoal};
use crate::error::{Error, Result};
use crate::logs::{Throttle, clip};
use msg::{
    GetPositionIkRequest, GetPositionIkResponse, Header, JointState, JointTrajectory,
    JointTrajectoryPoint, PointStamped, PoseStamped,
};

/// How the node runs.
#[derive(Debug, Clone)]
pub struct NodeConfig {
    /// The DDS domain (ROS_DOMAIN_ID), 0 ..= 232.
    pub domain_id: u16,
    /// The node's name.
    pub name: String,
    /// The robot's root frame: goals must name it (or leave `frame_id` empty).
    pub frame: String,
    /// Trajectory samples per second of motion.
    pub rate_hz: f64,
    /// DDS on 127.0.0.1 only: no multicast on any interface; peers on this machine are found
    /// by unicast to the well-known ports.
    pub loopback_only: bool,
    /// How long an IK request on `/compute_ik` may take when its own timeout is zero.
    pub ik_timeout: StdDuration,
    /// The FollowJointTrajectory action each motion is sent to
    /// (`/arm_controller/follow_joint_trajectory`); none: motions are only published.
    pub follow_joint_trajectory: Option<String>,
    /// How long the action's server may take to accept a goal, and to give its result after
    /// the trajectory's end.
    pub action_timeout: StdDuration,
    /// The prefix of the learnt frames on `/tf` ([`tf`]); `None`: none are broadcast.
    pub tf_prefix: Option<String>,
}

impl NodeConfig {
    /// Refuse a DDS domain past ROS 2's 232.
    pub fn check_domain(&self) -> Result<()> {
        if self.domain_id > 232 {
            return Err(Error::Invalid(format!(
                "ROS 2 domain {}: at most 232",
                self.domain_id
            )));
        }
        Ok(())
    }
}

/// The DDS domain named by `ROS_DOMAIN_ID` (0 when unset or empty), as every ROS 2 node reads it.
pub fn domain_from_env() -> Result<u16> {
    match std::env::var("ROS_DOMAIN_ID") {
        Ok(s) if !s.trim().is_empty() => match s.trim().parse::<u16>() {
            Ok(d) if d <= 232 => Ok(d),
            _ => Err(Error::Invalid(format!(
                "ROS_DOMAIN_ID = '{s}': a domain is a whole number in 0 ..= 232"
            ))),
        },
        _ => Ok(0),
    }
}

/// A message the node dropped: the field at fault and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejected {
    /// The message field at fault (`point`, `position[3]`, `header.frame_id`).
    pub field: String,
    /// Why the message was dropped.
    pub message: String,
}

impl std::fmt::Display for Rejected {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

fn rejected(field: impl Into<String>, message: impl Into<String>) -> Rejected {
    Rejected {
        field: field.into(),
        message: message.into(),
    }
}

/// A pose's position and orientation as a pose goal, every value finite and the quaternion
/// one the body takes (the fields named as in a PoseStamped: `pose.position.x`, ...).
fn pose_goal_of(pose: &msg::Pose) -> std::result::Result<PoseGoal, Rejected> {
    let p = pose.position;
    let o = pose.orientation;
    let named = [
        ("pose.position.x", p.x),
        ("pose.position.y", p.y),
        ("pose.position.z", p.z),
        ("pose.orientation.x", o.x),
        ("pose.orientation.y", o.y),
        ("pose.orientation.z", o.z),
        ("pose.orientation.w", o.w),
    ];
    if let Some((f, v)) = named.iter().find(|(_, v)| !v.is_finite()) {
        return Err(rejected(*f, format!("{v} is not finite")));
    }
    let orientation = Orientation::quaternion([o.w, o.x, o.y, o.z])
        .map_err(|e| rejected("pose.orientation", e.to_string()))?;
    Ok(PoseGoal {
        position_m: [p.x, p.y, p.z],
        orientation,
    })
}

/// Turns the node's messages into motions: the body, the last posture heard on
/// `/joint_states`, and the frame goals must be in.
pub struct Planner<'b> {
    body: &'b Body,
    frame: String,
    rate_hz: f64,
    q: Vec<f64>,
    heard: bool,
}

impl<'b> Planner<'b> {
    /// A planner for `body`, taking goals in `frame` and sampling motions at `rate_hz` (Hz);
    /// until a joint state is heard, motions start from the body's start posture.
    pub fn new(body: &'b Body, frame: &str, rate_hz: f64) -> Planner<'b> {
        Planner {
            body,
            frame: frame.to_string(),
            rate_hz,
            q: body.start().to_vec(),
            heard: false,
        }
    }

    /// The posture the next motion starts from (the body's start until a joint state is heard).
    pub fn posture(&self) -> &[f64] {
        &self.q
    }

    /// Whether a joint state has been taken.
    pub fn heard(&self) -> bool {
        self.heard
    }

    /// Takes the chain's joints from a joint state. Joints of other chains are ignored (a
    /// whole robot's state carries them); a state naming none of the chain's joints, names and
    /// positions of unequal count, a repeated name, a value that is not finite or outside the
    /// joint's limits drop the whole message. Returns how many joints it took.
    pub fn joint_state(&mut self, m: &JointState) -> std::result::Result<usize, Rejected> {
        let (q, count) = self.merged(m)?;
        if count == 0 {
            let joints = self.body.joint_names();
            return Err(rejected(
                "name",
                format!(
                    "none of [{}] is a joint of this chain ({})",
                    clip(&m.name.join(", ")),
                    joints.join(", ")
                ),
            ));
        }
        self.q = q;
        self.heard = true;
        Ok(count)
    }

    /// The last posture with the chain's joints that `m` names taken from it, checked as
    /// [`Planner::joint_state`] checks them, and how many it named.
    fn merged(&self, m: &JointState) -> std::result::Result<(Vec<f64>, usize), Rejected> {
        if m.name.len() != m.position.len() {
            return Err(rejected(
                "position",
                format!("{} values for {} names", m.position.len(), m.name.len()),
            ));
        }
        let joints = self.body.joint_names();
        let limits = self.body.limits();
        let mut q = self.q.clone();
        let mut taken = vec![false; joints.len()];
        for (i, (n, &v)) in m.name.iter().zip(&m.position).enumerate() {
            let Some(j) = joints.iter().position(|x| x == n) else {
                continue;
            };
            if taken[j] {
                return Err(rejected(
                    format!("name[{i}]"),
                    format!("'{}' is named twice", clip(n)),
                ));
            }
            let (lo, hi) = limits[j];
            if !v.is_finite() || v < lo || v > hi {
                return Err(rejected(
                    format!("position[{i}]"),
                    format!("joint '{n}' = {v}: not finite or outside its limits [{lo}, {hi}]"),
                ));
            }
            taken[j] = true;
            q[j] = v;
        }
        Ok((q, taken.iter().filter(|t| **t).count()))
    }

    /// The motion to a position goal, from the last posture.
    pub fn goal(&self, m: &PointStamped) -> std::result::Result<JointTrajectory, Rejected> {
        self.plan_goal(m).map(|p| p.trajectory).map_err(|(_, r)| r)
    }

    /// The motion to a pose goal, from the last posture (a body built with pose goals).
    pub fn pose_goal(&self, m: &PoseStamped) -> std::result::Result<JointTrajectory, Rejected> {
        self.plan_pose_goal(m)
            .map(|p| p.trajectory)
            .map_err(|(_, r)| r)
    }

    pub(crate) fn check_frame(&self, h: &Header) -> std::result::Result<(), Rejected> {
        if h.frame_id.is_empty() || h.frame_id == self.frame {
            Ok(())
        } else {
            Err(rejected(
                "header.frame_id",
                format!(
                    "unknown frame '{}': goals are in the robot's root frame '{}'",
                    clip(&h.frame_id),
                    self.frame
                ),
            ))
        }
    }

    /// A motion as a JointTrajectory: every sample with its time, positions and velocities
    /// (central differences; at rest at both ends). The header carries the goal's stamp, so a
    /// client can match the reply to its goal, and the root frame.
    fn trajectory(&self, goal: &Header, m: &Motion) -> JointTrajectory {
        let n = m.len();
        let points = (0..n)
            .map(|i| {
                let velocities = if i == 0 || i + 1 == n {
                    vec![0.0; m.dof]
                } else {
                    let dt = m.t_s[i + 1] - m.t_s[i - 1];
                    let (a, b) = (m.q_at(i - 1), m.q_at(i + 1));
                    (0..m.dof).map(|k| (b[k] - a[k]) / dt).collect()
                };
                JointTrajectoryPoint {
                    positions: m.q_at(i).to_vec(),
                    velocities,
                    accelerations: Vec::new(),
                    effort: Vec::new(),
                    time_from_start: Duration::from(StdDuration::from_secs_f64(m.t_s[i].max(0.0))),
                }
            })
            .collect();
        JointTrajectory {
            header: Header {
                stamp: goal.stamp,
                frame_id: self.frame.clone(),
            },
            joint_names: self
                .body
                .joint_names()
                .into_iter()
                .map(String::from)
                .collect(),
            points,
        }
    }
}

/// What the node did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NodeCounts {
    /// Joint states decoded on `/joint_states`.
    pub joint_states: u64,
    /// Goals decoded on `/bodyschema/goal` and `/bodyschema/pose_goal`.
    pub goals: u64,
    /// Trajectories published on `/bodyschema/joint_trajectory`.
    pub trajectories: u64,
    /// Answers published on `/bodyschema/goal_result`.
    pub results: u64,
    /// Goals sent to the FollowJointTrajectory action.
    pub executions: u64,
    /// Of those, executed by the controller.
    pub executed: u64,
    /// Messages dropped: undecodable, or refused (a joint state or a goal).
    pub dropped: u64,
    /// IK requests answered on `/compute_ik`.
    pub ik_requests: u64,
    /// Of those, answered with a solution.
    pub ik_solved: u64,
    /// Messages of learnt frames published on `/tf`, one per joint state taken.
    pub tf_messages: u64,
}

/// ROS 2's default QoS (rmw_qos_profile_default): reliable, volatile, keep last 10.
fn ros_default_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(StdDuration::from_millis(100)))
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

fn dds(what: &str, e: impl std::fmt::Debug) -> Error {
    Error::Invalid(format!("ROS 2 (DDS): {what}: {e:?}"))
}

/// The node's log: its own events in full, dropped messages throttled per topic and field.
struct Log<'a> {
    sink: &'a mut dyn FnMut(&str),
    throttle: Throttle,
}

impl Log<'_> {
    fn say(&mut self, line: &str) {
        (self.sink)(line);
    }

    /// A line caused by a peer's message on `topic`; `field` (`position[3]`) picks its budget,
    /// indices aside, so that one bad field cannot hide another.
    fn dropped(&mut self, topic: &str, field: &str, line: &str) {
        let mut cause = format!("{topic} ");
        let mut index = false;
        for c in field.chars() {
            match c {
                '[' => index = true,
                ']' => index = false,
                _ if index => continue,
                _ => {}
            }
            cause.push(c);
        }
        if let Some(l) = self.throttle.admit(&cause, std::time::Instant::now(), line) {
            (self.sink)(&l);
        }
    }

    /// Tells the counts held back in seconds that are over.
    fn tick(&mut self) {
        for l in self.throttle.flush(std::time::Instant::now()) {
            (self.sink)(&l);
        }
    }
}

/// Runs the node until `stop` is set (checked every 100 ms). `log` receives one line per
/// event worth telling: the node ready, a dropped message with its field (at most
/// [`crate::logs::LINES_PER_S`] a second per topic and field, then how many more were dropped).
pub fn run(
    body: &Body,
    cfg: &NodeConfig,
    stop: &AtomicBool,
    log: &mut dyn FnMut(&str),
) -> Result<NodeCounts> {
    cfg.check_domain()?;
    let mut planner = Planner::new(body, &cfg.frame, cfg.rate_hz);
    // A rate the body refuses is an error at start, not a dropped goal per message.
    body.check_motion_rate(cfg.rate_hz)?;
    let context = context(cfg)?;
    let node_name = NodeName::new("/", &cfg.name).map_err(|e| dds("node name", e))?;
    let mut node = context
        .new_node(node_name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| dds("node", e))?;
    let qos = ros_default_qos();
    let topic = |ns: &str, name: &str, pkg: &str, ty: &str| {
        let n = Name::new(ns, name).map_err(|e| dds("topic name", e))?;
        node.create_topic(&n, MessageTypeName::new(pkg, ty), &qos)
            .map_err(|e| dds(name, e))
    };
    let js_topic = topic("/", "joint_states", "sensor_msgs", "JointState")?;
    let goal_topic = topic("/bodyschema", "goal", "geometry_msgs", "PointStamped")?;
    let pose_topic = topic("/bodyschema", "pose_goal", "geometry_msgs", "PoseStamped")?;
    let traj_topic = topic(
        "/bodyschema",
        "joint_trajectory",
        "trajectory_msgs",
        "JointTrajectory",
    )?;
    let mut js_sub = node
        .create_subscription::<JointState>(&js_topic, None)
        .map_err(|e| dds("joint_states", e))?;
    let mut goal_sub = node
        .create_subscription::<PointStamped>(&goal_topic, None)
        .map_err(|e| dds("goal", e))?;
    let mut pose_sub = node
        .create_subscription::<PoseStamped>(&pose_topic, None)
        .map_err(|e| dds("pose_goal", e))?;
    let traj_pub = node
        .create_publisher::<JointTrajectory>(&traj_topic, None)
        .map_err(|e| dds("joint_trajectory", e))?;
    let mut answers = result::Answers::open(&mut node, cfg, traj_pub)?;
    let mut learnt_tf = match &cfg.tf_prefix {
        Some(p) => Some(tf::Broadcaster::new(&mut node, body, &cfg.frame, p)?),
        None => None,
    };
    // rmw_cyclonedds's mapping: each request and reply starts with the client's 64-bit id and
    // the request's sequence number, which the reply echoes.
    let mut ik_server = node
        .create_server::<GetPositionIkRequest, GetPositionIkResponse>(
            ServiceMapping::Cyclone,
            &Name::new("/", "compute_ik").map_err(|e| dds("service name", e))?,
            &ServiceTypeName::new("moveit_msgs", "GetPositionIK"),
            qos.clone(),
            qos.clone(),
        )
        .map_err(|e| dds("compute_ik", e))?;

    let mut poll = Poll::new().map_err(|e| dds("poll", e))?;
    for (sub, t) in [
        (
            &mut js_sub as &mut dyn ros2_client::dds::rustdds::mio1::event::Source,
            1,
        ),
        (&mut goal_sub, 2),
        (&mut pose_sub, 3),
        (&mut ik_server, 4),
    ] {
        poll.registry()
            .register(sub, Token(t), Interest::READABLE)
            .map_err(|e| dds("poll", e))?;
    }
    let mut events = Events::with_capacity(16);
    let mut counts = NodeCounts::default();
    let mut log = Log {
        sink: log,
        throttle: Throttle::default(),
    };
    announce(&mut log, cfg, body, &answers, learnt_tf.as_ref());
    while !stop.load(Ordering::SeqCst) {
        match poll.poll(&mut events, Some(answers.poll_interval())) {
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            r => r.map_err(|e| dds("poll", e))?,
        }
        // Readiness is edge-triggered: drain every subscription on each wake-up.
        while let Some(m) = take(&mut js_sub, "/joint_states", &mut counts, &mut log) {
            counts.joint_states += 1;
            let taken = planner.joint_state(&m);
            answers.joint_state(&taken);
            if let Err(r) = taken {
                counts.dropped += 1;
                log.dropped(
                    "/joint_states",
                    &r.field,
                    &format!("dropped /joint_states: {r}"),
                );
            } else if let Some(b) = &mut learnt_tf {
                match b.send(body, planner.posture(), m.header.stamp) {
                    Ok(()) => counts.tf_messages += 1,
                    Err(e) => log.dropped("/tf", "publish", &format!("publishing /tf: {e}")),
                }
            }
        }
        while let Some(m) = take(&mut goal_sub, "/bodyschema/goal", &mut counts, &mut log) {
            let t0 = Instant::now();
            let t = planner.plan_goal(&m);
            answers.goal("/bodyschema/goal", &m.header, t, t0, &mut counts, &mut log);
        }
        while let Some(m) = take(
            &mut pose_sub,
            "/bodyschema/pose_goal",
            &mut counts,
            &mut log,
        ) {
            let t0 = Instant::now();
            let t = planner.plan_pose_goal(&m);
            let topic = "/bodyschema/pose_goal";
            answers.goal(topic, &m.header, t, t0, &mut counts, &mut log);
        }
        answers.poll(&mut counts, &mut log);
        serve_ik(&planner, &ik_server, cfg.ik_timeout, &mut counts, &mut log);
        log.tick();
    }
    answers.stop(&mut counts, &mut log);
    for l in log.throttle.drain() {
        log.say(&l);
    }
    Ok(counts)
}

/// The node's first lines: what it is, where its motions go, the learnt frames it sends.
fn announce(
    log: &mut Log,
    cfg: &NodeConfig,
    body: &Body,
    answers: &result::Answers,
    learnt_tf: Option<&tf::Broadcaster>,
) {
    log.say(&format!(
        "ROS 2 node /{} on domain {}: {} joints, goals in frame '{}', motions {}",
        cfg.name,
        cfg.domain_id,
        body.dof(),
        cfg.frame,
        answers.sink()
    ));
    if let Some(b) = learnt_tf {
        let ids = b.frame_ids();
        log.say(&format!(
            "learnt frames on /tf under '{}': {} frames ({})",
            ids[0],
            ids.len() - 1,
            clip(&ids[1..].join(", "))
        ));
    }
}

/// The node's DDS context: on the domain, on 127.0.0.1 only where asked.
fn context(cfg: &NodeConfig) -> Result<Context> {
    if cfg.loopback_only {
        let dp = DomainParticipantBuilder::new(cfg.domain_id)
            .with_only_networks([std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST)])
            .build()
            .map_err(|e| dds("participant", e))?;
        Context::from_domain_participant(dp).map_err(|e| dds("context", e))
    } else {
        Context::with_options(ContextOptions::new().domain_id(cfg.domain_id))
            .map_err(|e| dds("context", e))
    }
}

/// Answers every IK request waiting. One that cannot be decoded has no request id to answer
/// to: it is logged and dropped.
fn serve_ik(
    planner: &Planner,
    server: &ros2_client::Server<GetPositionIkRequest, GetPositionIkResponse>,
    default_timeout: StdDuration,
    counts: &mut NodeCounts,
    log: &mut Log,
) {
    const TOPIC: &str = "/compute_ik";
    loop {
        match server.receive_request() {
            Ok(None) => return,
            Ok(Some((id, req))) => {
                let a = planner.ik(&req.ik_request, default_timeout);
                counts.ik_requests += 1;
                let solved = a.response.error_code.val == msg::error_code::SUCCESS;
                counts.ik_solved += u64::from(solved);
                log.dropped(TOPIC, &a.field, &a.line);
                if let Err(e) = server.send_response(id, a.response) {
                    let line = format!("replying on {TOPIC}: {}", clip(&format!("{e:?}")));
                    log.dropped(TOPIC, "reply", &line);
                }
            }
            Err(e) => {
                counts.dropped += 1;
                let line = format!(
                    "dropped a request on {TOPIC}: cannot decode it ({})",
                    clip(&format!("{e:?}"))
                );
                log.dropped(TOPIC, "decode", &line);
                // The next wake-up (at most 100 ms on) drains the rest.
                return;
            }
        }
    }
}

/// The next message of a subscription; one that cannot be decoded is counted as dropped.
fn take<M: 'static + serde::de::DeserializeOwned>(
    sub: &mut ros2_client::Subscription<M>,
    topic: &str,
    counts: &mut NodeCounts,
    log: &mut Log,
) -> Option<M> {
    match sub.take() {
        Ok(Some((m, _))) => Some(m),
        Ok(None) => None,
        Err(e) => {
            counts.dropped += 1;
            let line = format!(
                "dropped a message on {topic}: cannot decode it ({})",
                clip(&format!("{e:?}"))
            );
            log.dropped(topic, "decode", &line);
            None
        }
    }
}
