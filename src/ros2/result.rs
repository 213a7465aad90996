//! Every goal answered: one bodyschema_msgs/msg/GoalResult on `/bodyschema/goal_result` for
//! each goal the node decodes (`ros2/bodyschema_msgs/msg/GoalResult.msg`): whether the body
//! planned it, and why not, and when the node executes through a FollowJointTrajectory action,
//! how the execution ended. No ROS package defines such an answer for a goal sent on a topic,
//! hence a message of the node's own.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use ros2_client::{MessageTypeName, Name, Node};

use super::action::Executor;
use super::msg::{Header, JointTrajectory, PointStamped, PoseStamped};
use super::{
    Log, NodeConfig, NodeCounts, Planner, Rejected, clip, dds, pose_goal_of, rejected,
    ros_default_qos,
};
use crate::body::Sureness;
use crate::error::Result;

/// bodyschema_msgs/msg/GoalResult: the answer to one goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalResult {
    /// The goal's stamp (a client matches the answer to its goal by it) and the root frame.
    pub header: Header,
    /// The topic the goal came on.
    pub goal_topic: String,
    /// One of [`plan`].
    pub plan: u8,
    /// The message field at fault (`point.x`, `header.frame_id`); empty when planned.
    pub field: String,
    /// Why the goal was not planned; empty when planned.
    pub reason: String,
    /// From the goal's arrival to its motion published or sent to the controller (s); 0 when
    /// none was.
    pub send_s: f64,
    /// One of [`execution`].
    pub execution: u8,
    /// The FollowJointTrajectory action the motion went to; empty when none.
    pub action: String,
    /// The controller's result code (control_msgs' FollowJointTrajectory `error_code`), 0 when
    /// it gave none.
    pub error_code: i32,
    /// The controller's `error_string`.
    pub error_string: String,
    /// The node's words on how the execution ended.
    pub execution_reason: String,
    /// Feedback messages the controller sent for this goal.
    pub feedback_count: u32,
    /// The largest |error| of a joint's position in that feedback (rad or m).
    pub largest_error: f64,
    /// The joint it was at.
    pub largest_error_joint: String,
    /// The error the schema expects of the goal's point at the final posture, 1σ (m); NaN when
    /// the schema has no posterior (an MLP, the exact body) or the goal was not planned.
    pub expected_error: f64,
    /// The same error's 95 % radius (m); NaN as `expected_error`.
    pub expected_error_95: f64,
    /// The tolerance `expected_error_95` is judged against (m): the reach tolerance; NaN as
    /// `expected_error`.
    pub tolerance: f64,
}

impl ros2_client::Message for GoalResult {}

impl GoalResult {
    /// The answer to a goal from `topic` stamped as `header`, in the root frame `frame`, as
    /// planning left it (before any execution): planned, reached or unsure with the schema's
    /// expected error at the goal, or refused with the field and why.
    pub fn of_plan(
        topic: &str,
        header: &Header,
        frame: &str,
        planned: &std::result::Result<Planned, Refusal>,
    ) -> GoalResult {
        let mut result = GoalResult {
            header: Header {
                stamp: header.stamp,
                frame_id: frame.to_string(),
            },
            goal_topic: topic.to_string(),
            plan: plan::REACHED,
            field: String::new(),
            reason: String::new(),
            send_s: 0.0,
            execution: execution::NONE,
            action: String::new(),
            error_code: 0,
            error_string: String::new(),
            execution_reason: String::new(),
            feedback_count: 0,
            largest_error: 0.0,
            largest_error_joint: String::new(),
            expected_error: f64::NAN,
            expected_error_95: f64::NAN,
            tolerance: f64::NAN,
        };
        match planned {
            Ok(p) => {
                if let Some(e) = &p.sureness {
                    result.expected_error = e.sigma_mm * 1e-3;
                    result.expected_error_95 = e.p95_mm * 1e-3;
                    result.tolerance = e.tolerance_mm * 1e-3;
                    if let Some(why) = e.reason() {
                        result.plan = plan::UNSURE;
                        result.reason = why;
                    }
                }
            }
            Err((code, r)) => {
                result.plan = *code;
                result.field = r.field.clone();
                result.reason = r.message.clone();
            }
        }
        result
    }
}

/// GoalResult's `plan`.
pub mod plan {
    /// The body reaches the goal: its motion was published (and sent, when executing).
    pub const REACHED: u8 = 0;
    /// Out of reach: the body's best stays too far from the goal.
    pub const UNREACHABLE: u8 = 1;
    /// Outside the volume the schema was learnt in: its "reached" would be an extrapolation.
    pub const OUTSIDE_LEARNT_VOLUME: u8 = 2;
    /// The goal or the node's state is not one it can plan from (a frame, a value, a joint state).
    pub const REJECTED: u8 = 3;
    /// Reached in the body model and its motion published (and sent, when executing), but the
    /// schema is unsure there: its 95 % error at the goal exceeds the tolerance, or the goal's
    /// point moves with numbers its looks have not identified. `reason` says which.
    pub const UNSURE: u8 = 4;
}

/// A goal planned: its motion, and how sure the body model is where it ends (`None` without a
/// posterior).
#[derive(Debug, Clone)]
pub struct Planned {
    /// The motion.
    pub trajectory: JointTrajectory,
    /// The schema's expected error at the goal, and whether it is unsure there.
    pub sureness: Option<Sureness>,
}

/// GoalResult's `execution`.
pub mod execution {
    /// Not executed: the node does not execute, or the goal was not planned.
    pub const NONE: u8 = 0;
    /// The controller executed the motion.
    pub const SUCCEEDED: u8 = 1;
    /// The controller aborted it: `error_code` and `error_string` say why.
    pub const ABORTED: u8 = 2;
    /// The controller refused the goal.
    pub const GOAL_REJECTED: u8 = 3;
    /// The controller did not answer in time.
    pub const TIMED_OUT: u8 = 4;
    /// Cancelled: by a newer goal, by `/bodyschema/cancel`, or by the controller.
    pub const CANCELED: u8 = 5;
    /// The node could not send the goal, or not read the controller's answer.
    pub const FAILED: u8 = 6;
}

/// Why a goal was not planned: a [`plan`] code and the field at fault.
pub type Refusal = (u8, Rejected);

impl Planner<'_> {
    /// The motion to a position goal from the last posture, or the [`plan`] code and why not.
    pub fn plan_goal(&self, m: &PointStamped) -> std::result::Result<Planned, Refusal> {
        let bad = |r: Rejected| (plan::REJECTED, r);
        self.check_frame(&m.header).map_err(bad)?;
        let p = [m.point.x, m.point.y, m.point.z];
        if let Some(k) = p.iter().position(|v| !v.is_finite()) {
            return Err(bad(rejected(
                ["point.x", "point.y", "point.z"][k],
                format!("{} is not finite", p[k]),
            )));
        }
        let im = self
            .body
            .imagine(p, &self.q, self.rate_hz)
            .map_err(|e| bad(rejected("point", e.to_string())))?;
        if !im.reach.reached() {
            return Err((
                plan::UNREACHABLE,
                rejected(
                    "point",
                    format!(
                        "out of reach: the body's best is {:.1} mm away",
                        im.reach.residual_m * 1e3
                    ),
                ),
            ));
        }
        if !im.trusted {
            return Err((
                plan::OUTSIDE_LEARNT_VOLUME,
                rejected(
                    "point",
                    "outside the volume the schema was learnt in (it would extrapolate)",
                ),
            ));
        }
        Ok(Planned {
            trajectory: self.trajectory(&m.header, &im.motion),
            sureness: im.reach.sureness,
        })
    }

    /// The motion to a pose goal from the last posture, or the [`plan`] code and why not.
    pub fn plan_pose_goal(&self, m: &PoseStamped) -> std::result::Result<Planned, Refusal> {
        let bad = |r: Rejected| (plan::REJECTED, r);
        self.check_frame(&m.header).map_err(bad)?;
        let goal = pose_goal_of(&m.pose).map_err(bad)?;
        let (r, motion) = self
            .body
            .pose_motion_from(&goal, &self.q, self.rate_hz)
            .map_err(|e| bad(rejected("pose", e.to_string())))?;
        if !r.reach.reached() {
            return Err((
                plan::UNREACHABLE,
                rejected(
                    "pose",
                    format!(
                        "out of reach: the body's best is {:.1} mm and {:.2}° away",
                        r.reach.residual_m * 1e3,
                        r.orientation_error_rad.to_degrees()
                    ),
                ),
            ));
        }
        Ok(Planned {
            trajectory: self.trajectory(&m.header, &motion),
            sureness: r.reach.sureness,
        })
    }
}

/// What the node knows of `/joint_states`, for the goals that start from it.
#[derive(Debug, Default)]
struct Heard {
    /// A joint state of the chain has been taken.
    any: bool,
    /// The last state that named the chain's joints was dropped: the posture is stale.
    stale: Option<Rejected>,
    /// The last state dropped, whatever its fault.
    last_dropped: Option<Rejected>,
}

/// Where a motion and a goal's result are published: DDS, or rmw_zenoh ([`super::zenoh`]).
pub(super) trait Outlet {
    /// Publishes a motion on `/bodyschema/joint_trajectory`.
    fn trajectory(&mut self, t: &JointTrajectory) -> std::result::Result<(), String>;
    /// Publishes an answer on `/bodyschema/goal_result`.
    fn result(&mut self, r: &GoalResult) -> std::result::Result<(), String>;
}

/// The DDS publishers of both topics.
struct DdsOutlet {
    results: ros2_client::Publisher<GoalResult>,
    trajectories: ros2_client::Publisher<JointTrajectory>,
}

impl Outlet for DdsOutlet {
    fn trajectory(&mut self, t: &JointTrajectory) -> std::result::Result<(), String> {
        self.trajectories
            .publish(t.clone())
            .map_err(|e| format!("{e:?}"))
    }

    fn result(&mut self, r: &GoalResult) -> std::result::Result<(), String> {
        self.results
            .publish(r.clone())
            .map_err(|e| format!("{e:?}"))
    }
}

/// The node's answers: `/bodyschema/goal_result`, the trajectory topic, and the controller
/// when it executes.
pub(super) struct Answers {
    out: Box<dyn Outlet>,
    /// `/bodyschema/cancel` (DDS only).
    cancels: Option<ros2_client::Subscription<Empty>>,
    executor: Option<Executor>,
    frame: String,
    heard: Heard,
}

pub(super) const RESULT_TOPIC: &str = "/bodyschema/goal_result";
pub(super) const TRAJECTORY_TOPIC: &str = "/bodyschema/joint_trajectory";
const CANCEL_TOPIC: &str = "/bodyschema/cancel";

/// std_msgs/msg/Empty as rmw_cyclonedds sends it: one placeholder byte.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Empty {
    /// Always 0.
    pub structure_needs_at_least_one_member: u8,
}

impl Answers {
    /// The result topic, `/bodyschema/cancel` and, with `cfg.follow_joint_trajectory`, the
    /// action client, on `node`; motions also go out on `trajectories`.
    pub(super) fn open(
        node: &mut Node,
        cfg: &NodeConfig,
        trajectories: ros2_client::Publisher<JointTrajectory>,
    ) -> Result<Answers> {
        let qos = ros_default_qos();
        let name = |base: &str| Name::new("/bodyschema", base).map_err(|e| dds("topic name", e));
        let results_topic = node
            .create_topic(
                &name("goal_result")?,
                MessageTypeName::new("bodyschema_msgs", "GoalResult"),
                &qos,
            )
            .map_err(|e| dds(RESULT_TOPIC, e))?;
        let cancel_topic = node
            .create_topic(
                &name("cancel")?,
                MessageTypeName::new("std_msgs", "Empty"),
                &qos,
            )
            .map_err(|e| dds(CANCEL_TOPIC, e))?;
        let results = node
            .create_publisher::<GoalResult>(&results_topic, None)
            .map_err(|e| dds(RESULT_TOPIC, e))?;
        let cancels = node
            .create_subscription::<Empty>(&cancel_topic, None)
            .map_err(|e| dds(CANCEL_TOPIC, e))?;
        let executor = match &cfg.follow_joint_trajectory {
            Some(a) => Some(Executor::new(node, a, cfg.action_timeout)?),
            None => None,
        };
        Ok(Answers {
            out: Box::new(DdsOutlet {
                results,
                trajectories,
            }),
            cancels: Some(cancels),
            executor,
            frame: cfg.frame.clone(),
            heard: Heard::default(),
        })
    }

    /// Answers published through `out` only: no action to execute through, no cancel topic.
    pub(super) fn topics_only(cfg: &NodeConfig, out: Box<dyn Outlet>) -> Answers {
        Answers {
            out,
            cancels: None,
            executor: None,
            frame: cfg.frame.clone(),
            heard: Heard::default(),
        }
    }

    /// Where motions go, for the node's first line.
    pub(super) fn sink(&self) -> String {
        match &self.executor {
            Some(e) => format!("to {} and {TRAJECTORY_TOPIC}", e.action()),
            None => format!("on {TRAJECTORY_TOPIC}"),
        }
    }

    /// How long the node may sleep: briefly while the controller runs a motion (the action's
    /// readers are polled, not woken on).
    pub(super) fn poll_interval(&self) -> std::time::Duration {
        let busy = self.executor.as_ref().is_some_and(Executor::busy);
        std::time::Duration::from_millis(if busy { 5 } else { 100 })
    }

    /// Notes a joint state taken or dropped.
    pub(super) fn joint_state(&mut self, r: &std::result::Result<usize, Rejected>) {
        match r {
            Ok(_) => {
                self.heard.any = true;
                self.heard.stale = None;
            }
            Err(e) => {
                // A state of other joints only (another chain's, a gripper's) says nothing of
                // this chain's posture; any other fault makes the posture stale.
                if e.field != "name" {
                    self.heard.stale = Some(e.clone());
                }
                self.heard.last_dropped = Some(e.clone());
            }
        }
    }

    /// Why a planned motion cannot go out from the posture the node holds, if it cannot.
    fn posture_fault(&self) -> Option<Rejected> {
        let h = &self.heard;
        if let Some(s) = &h.stale {
            return Some(rejected(
                format!("joint_states.{}", s.field),
                format!(
                    "the last joint state of this chain was dropped ({}): its posture is not \
                     known",
                    s.message
                ),
            ));
        }
        if h.any {
            return None;
        }
        match (&h.last_dropped, &self.executor) {
            (Some(d), _) => Some(rejected(
                format!("joint_states.{}", d.field),
                format!(
                    "no joint state of this chain heard; the last one was dropped: {}",
                    d.message
                ),
            )),
            (None, Some(_)) => Some(rejected(
                "joint_states",
                "no joint state heard yet: a motion sent to the controller must start at the \
                 robot's posture",
            )),
            (None, None) => None,
        }
    }

    /// Answers one goal from `topic`, taken at `t0`: its motion published and sent, or its
    /// result at once.
    pub(super) fn goal(
        &mut self,
        topic: &str,
        header: &Header,
        planned: std::result::Result<Planned, Refusal>,
        t0: Instant,
        counts: &mut NodeCounts,
        log: &mut Log,
    ) {
        counts.goals += 1;
        let planned = planned.and_then(|t| match self.posture_fault() {
            Some(f) => Err((plan::REJECTED, f)),
            None => Ok(t),
        });
        let mut result = GoalResult::of_plan(topic, header, &self.frame, &planned);
        let t = match planned {
            Ok(p) => p.trajectory,
            Err((_, r)) => {
                counts.dropped += 1;
                log.dropped(topic, &r.field, &format!("dropped {topic}: {r}"));
                self.publish(result, counts, log);
                return;
            }
        };
        match self.out.trajectory(&t) {
            Ok(()) => counts.trajectories += 1,
            Err(e) => log.dropped(
                TRAJECTORY_TOPIC,
                "publish",
                &format!("publishing {TRAJECTORY_TOPIC}: {}", clip(&e)),
            ),
        }
        let Some(ex) = self.executor.as_mut() else {
            result.send_s = t0.elapsed().as_secs_f64();
            self.publish(result, counts, log);
            return;
        };
        let (preempted, sent) = ex.send(t, result, t0);
        counts.executions += 1;
        if let Some(p) = preempted {
            self.publish(p, counts, log);
        }
        if let Err(r) = sent {
            self.publish(r, counts, log);
        }
    }

    /// Cancels the motion the controller runs, on a request.
    pub(super) fn cancel(&mut self, counts: &mut NodeCounts, log: &mut Log) {
        // Throttled as a peer's message is: cancels can come in a flood.
        let Some(ex) = self.executor.as_mut() else {
            let line =
                "/bodyschema/cancel: the node executes nothing (no --follow-joint-trajectory)";
            log.dropped(CANCEL_TOPIC, "cancel", line);
            return;
        };
        match ex.cancel("cancelled on /bodyschema/cancel") {
            Some(r) => self.publish(r, counts, log),
            None => log.dropped(
                CANCEL_TOPIC,
                "cancel",
                "/bodyschema/cancel: no motion running",
            ),
        }
    }

    /// On the node's stop: the motion running is cancelled and its goal answered, since nobody
    /// will follow it any more.
    pub(super) fn stop(&mut self, counts: &mut NodeCounts, log: &mut Log) {
        if let Some(r) = self
            .executor
            .as_mut()
            .and_then(|ex| ex.cancel("the node stopped"))
        {
            self.publish(r, counts, log);
        }
    }

    /// Takes cancel requests, follows the controller, and answers the goal it ran once it
    /// ends.
    pub(super) fn poll(&mut self, counts: &mut NodeCounts, log: &mut Log) {
        let mut cancels = 0;
        if let Some(c) = self.cancels.as_mut() {
            while super::take(c, CANCEL_TOPIC, counts, log).is_some() {
                cancels += 1;
            }
        }
        for _ in 0..cancels {
            self.cancel(counts, log);
        }
        let Some(ex) = self.executor.as_mut() else {
            return;
        };
        if let Some(r) = ex.poll(Instant::now()) {
            self.publish(r, counts, log);
        }
    }

    fn publish(&mut self, r: GoalResult, counts: &mut NodeCounts, log: &mut Log) {
        if r.execution == execution::SUCCEEDED {
            counts.executed += 1;
        }
        if r.execution != execution::NONE && r.execution != execution::SUCCEEDED {
            let code = if r.error_string.is_empty() && r.error_code == 0 {
                String::new()
            } else {
                format!(" (error_code {}: {})", r.error_code, clip(&r.error_string))
            };
            log.dropped(
                &r.action,
                &format!("execution {}", r.execution),
                &format!("{}: {}{code}", r.action, r.execution_reason),
            );
        }
        match self.out.result(&r) {
            Ok(()) => counts.results += 1,
            Err(e) => log.dropped(
                RESULT_TOPIC,
                "publish",
                &format!("publishing {RESULT_TOPIC}: {}", clip(&e)),
            ),
        }
    }
}
