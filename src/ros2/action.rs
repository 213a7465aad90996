//! Execution through ros2_control: each planned motion sent as a
//! control_msgs/action/FollowJointTrajectory goal (ros2-client's [`ActionClient`], rmw_cyclonedds's
//! service mapping), its feedback followed and its result turned into the goal's
//! [`GoalResult`](super::result::GoalResult).
//!
//! One motion runs at a time: a newer motion, or a message on `/bodyschema/cancel`, cancels the
//! one running (its result says so at once; the controller's own answer to the cancel is not
//! awaited). A server that does not answer the goal within the timeout, or gives no result
//! within the trajectory's length plus the timeout, times the goal out (and the goal is
//! cancelled, in case the controller runs it after all).

use std::time::{Duration as StdDuration, Instant};

use ros2_client::action::{ActionClientQosPolicies, GoalId, GoalStatusEnum};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{ActionClient, ActionTypeName, Name, Node, RmwRequestId, ServiceMapping};
use serde::{Deserialize, Serialize};

use super::msg::{Duration, Header, JointTrajectory, JointTrajectoryPoint, Transform, Twist};
use super::result::{GoalResult, execution};
use super::{clip, ros_default_qos};
use crate::error::{Error, Result};

// control_msgs/action/FollowJointTrajectory as Jazzy defines it (control_msgs 5.x), with the
// types it nests, field for field: CDR carries no names.

/// control_msgs/msg/JointTolerance (0: the controller's default; -1: no limit).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointTolerance {
    /// The joint.
    pub name: String,
    /// Position tolerance (rad or m).
    pub position: f64,
    /// Velocity tolerance (rad/s or m/s).
    pub velocity: f64,
    /// Acceleration tolerance (rad/s² or m/s²).
    pub acceleration: f64,
}

/// control_msgs/msg/JointComponentTolerance, for multi-DOF joints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointComponentTolerance {
    /// The joint.
    pub joint_name: String,
    /// X_AXIS = 1, Y_AXIS, Z_AXIS, TRANSLATION, ROTATION.
    pub component: u16,
    /// Position tolerance.
    pub position: f64,
    /// Velocity tolerance.
    pub velocity: f64,
    /// Acceleration tolerance.
    pub acceleration: f64,
}

/// trajectory_msgs/msg/MultiDOFJointTrajectoryPoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MultiDofJointTrajectoryPoint {
    /// Each joint's transform.
    pub transforms: Vec<Transform>,
    /// Each joint's velocity.
    pub velocities: Vec<Twist>,
    /// Each joint's acceleration.
    pub accelerations: Vec<Twist>,
    /// Time of this point from the trajectory's start.
    pub time_from_start: Duration,
}

/// trajectory_msgs/msg/MultiDOFJointTrajectory.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MultiDofJointTrajectory {
    /// Stamp and frame.
    pub header: Header,
    /// The joints each point lists.
    pub joint_names: Vec<String>,
    /// The points.
    pub points: Vec<MultiDofJointTrajectoryPoint>,
}

/// FollowJointTrajectory's goal.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FollowJointTrajectoryGoal {
    /// The motion of the single-DOF joints.
    pub trajectory: JointTrajectory,
    /// The motion of multi-DOF joints (empty: the node drives a chain of single-DOF joints).
    pub multi_dof_trajectory: MultiDofJointTrajectory,
    /// Tolerances along the way (empty: the controller's defaults).
    pub path_tolerance: Vec<JointTolerance>,
    /// Multi-DOF tolerances along the way.
    pub component_path_tolerance: Vec<JointComponentTolerance>,
    /// Tolerances at the end (empty: the controller's defaults).
    pub goal_tolerance: Vec<JointTolerance>,
    /// Multi-DOF tolerances at the end.
    pub component_goal_tolerance: Vec<JointComponentTolerance>,
    /// Leeway after the trajectory's end (zero: the controller's default).
    pub goal_time_tolerance: Duration,
}

/// FollowJointTrajectory's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FollowJointTrajectoryResult {
    /// One of [`error_code`].
    pub error_code: i32,
    /// The controller's words on it.
    pub error_string: String,
}

/// FollowJointTrajectory's result codes.
pub mod error_code {
    /// The motion was executed.
    pub const SUCCESSFUL: i32 = 0;
    /// The goal was not valid (e.g. its trajectory is in the past).
    pub const INVALID_GOAL: i32 = -1;
    /// The goal's joints are not the controller's.
    pub const INVALID_JOINTS: i32 = -2;
    /// The goal's header stamp is too old.
    pub const OLD_HEADER_TIMESTAMP: i32 = -3;
    /// A joint left its path tolerance.
    pub const PATH_TOLERANCE_VIOLATED: i32 = -4;
    /// A joint ended outside its goal tolerance.
    pub const GOAL_TOLERANCE_VIOLATED: i32 = -5;
}

/// The name control_msgs gives a result code.
pub fn error_code_name(c: i32) -> &'static str {
    match c {
        error_code::SUCCESSFUL => "SUCCESSFUL",
        error_code::INVALID_GOAL => "INVALID_GOAL",
        error_code::INVALID_JOINTS => "INVALID_JOINTS",
        error_code::OLD_HEADER_TIMESTAMP => "OLD_HEADER_TIMESTAMP",
        error_code::PATH_TOLERANCE_VIOLATED => "PATH_TOLERANCE_VIOLATED",
        error_code::GOAL_TOLERANCE_VIOLATED => "GOAL_TOLERANCE_VIOLATED",
        _ => "an unknown code",
    }
}

/// FollowJointTrajectory's feedback.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FollowJointTrajectoryFeedback {
    /// Stamp of the sample.
    pub header: Header,
    /// The joints of `desired`, `actual` and `error`.
    pub joint_names: Vec<String>,
    /// Where the joints should be.
    pub desired: JointTrajectoryPoint,
    /// Where they are.
    pub actual: JointTrajectoryPoint,
    /// The difference.
    pub error: JointTrajectoryPoint,
    /// Multi-DOF joints.
    pub multi_dof_joint_names: Vec<String>,
    /// Where they should be.
    pub multi_dof_desired: MultiDofJointTrajectoryPoint,
    /// Where they are.
    pub multi_dof_actual: MultiDofJointTrajectoryPoint,
    /// The difference.
    pub multi_dof_error: MultiDofJointTrajectoryPoint,
}

impl ros2_client::Message for FollowJointTrajectoryGoal {}
impl ros2_client::Message for FollowJointTrajectoryResult {}
impl ros2_client::Message for FollowJointTrajectoryFeedback {}

/// `action` as a ROS 2 name, or an error naming the flag that gave it.
pub fn action_name(action: &str) -> Result<Name> {
    Name::parse(action).map_err(|e| {
        Error::Invalid(format!(
            "--follow-joint-trajectory '{}': not a ROS 2 action name, e.g. \
             /arm_controller/follow_joint_trajectory ({e:?})",
            clip(action)
        ))
    })
}

type Client = ActionClient<
    FollowJointTrajectoryGoal,
    FollowJointTrajectoryResult,
    FollowJointTrajectoryFeedback,
>;

/// Where a goal sent to the controller is.
enum Stage {
    /// Sent; the accept or reject not yet heard.
    Sent(RmwRequestId),
    /// Accepted; the result asked for.
    Running(RmwRequestId),
}

/// The motion the controller runs.
struct Running {
    result: GoalResult,
    goal_id: GoalId,
    stage: Stage,
    deadline: Instant,
    /// The trajectory's length.
    length: StdDuration,
    feedback: u32,
    /// The largest |error| in the feedback, with its joint.
    worst: Option<(f64, String)>,
}

/// The node's side of FollowJointTrajectory.
pub(super) struct Executor {
    client: Client,
    action: String,
    timeout: StdDuration,
    running: Option<Running>,
}

impl Executor {
    /// An action client of `action` (e.g. `/arm_controller/follow_joint_trajectory`), waiting
    /// `timeout` for the server's answers.
    pub(super) fn new(node: &mut Node, action: &str, timeout: StdDuration) -> Result<Executor> {
        let name = action_name(action)?;
        let qos = ros_default_qos();
        // ROS 2's action status QoS: reliable, transient local, keep last 1.
        let status = qos
            .clone()
            .reliability_reliable(WhenFull::Wait(StdDuration::from_millis(100)))
            .durability(Durability::TransientLocal)
            .history(History::KeepLast { depth: 1 });
        let client = node
            .create_action_client(
                ServiceMapping::Cyclone,
                &name,
                &ActionTypeName::new("control_msgs", "FollowJointTrajectory"),
                ActionClientQosPolicies {
                    goal_service: qos.clone(),
                    result_service: qos.clone(),
                    cancel_service: qos.clone(),
                    feedback_subscription: qos,
                    status_subscription: status,
                },
            )
            .map_err(|e| super::dds(action, e))?;
        Ok(Executor {
            client,
            action: action.to_string(),
            timeout,
            running: None,
        })
    }

    /// The action's name.
    pub(super) fn action(&self) -> &str {
        &self.action
    }

    /// Whether a motion is running (the node then looks at the action more often).
    pub(super) fn busy(&self) -> bool {
        self.running.is_some()
    }

    /// Sends `t` to the controller as the motion for `result`'s goal, taken at `t0` (its header
    /// stamp zeroed: the controller starts it on receipt). A motion running is cancelled first: its result
    /// comes back. A goal that cannot be written is answered at once (`Err`).
    pub(super) fn send(
        &mut self,
        mut t: JointTrajectory,
        mut result: GoalResult,
        t0: Instant,
    ) -> (Option<GoalResult>, std::result::Result<(), GoalResult>) {
        let preempted = self.cancel(&format!(
            "a newer goal (stamp {}.{:09}) preempted it",
            result.header.stamp.to_nanos() / 1_000_000_000,
            result.header.stamp.to_nanos().rem_euclid(1_000_000_000)
        ));
        result.action = self.action.clone();
        let length = t.points.last().map_or(StdDuration::ZERO, |p| {
            StdDuration::from_nanos(p.time_from_start.to_nanos().max(0) as u64)
        });
        t.header.stamp = super::msg::Time::ZERO;
        let goal = FollowJointTrajectoryGoal {
            trajectory: t,
            multi_dof_trajectory: MultiDofJointTrajectory {
                header: Header {
                    stamp: super::msg::Time::ZERO,
                    frame_id: String::new(),
                },
                joint_names: Vec::new(),
                points: Vec::new(),
            },
            path_tolerance: Vec::new(),
            component_path_tolerance: Vec::new(),
            goal_tolerance: Vec::new(),
            component_goal_tolerance: Vec::new(),
            goal_time_tolerance: Duration::from(StdDuration::ZERO),
        };
        let sent = self.client.send_goal(goal);
        result.send_s = t0.elapsed().as_secs_f64();
        match sent {
            Ok((req, goal_id)) => {
                self.running = Some(Running {
                    result,
                    goal_id,
                    stage: Stage::Sent(req),
                    deadline: Instant::now() + self.timeout,
                    length,
                    feedback: 0,
                    worst: None,
                });
                (preempted, Ok(()))
            }
            Err(e) => {
                result.execution = execution::FAILED;
                result.execution_reason = format!(
                    "could not send the goal to {}: {}",
                    self.action,
                    clip(&format!("{e:?}"))
                );
                (preempted, Err(result))
            }
        }
    }

    /// Cancels the motion running, if any, and returns its result (CANCELED, `why`).
    pub(super) fn cancel(&mut self, why: &str) -> Option<GoalResult> {
        let r = self.running.take()?;
        // A failed write leaves the controller running it; the result says so.
        let sent = self.client.cancel_goal(r.goal_id).is_ok();
        let mut result = finish(r, execution::CANCELED);
        result.execution_reason = if sent {
            format!("{why}: cancel requested from {}", self.action)
        } else {
            format!(
                "{why}: the cancel request to {} could not be sent",
                self.action
            )
        };
        Some(result)
    }

    /// Takes what the server sent: feedback, the accept or reject, the result; and times the
    /// goal out when its deadline has passed. Returns the running goal's result once it ends.
    pub(super) fn poll(&mut self, now: Instant) -> Option<GoalResult> {
        // Answers nobody waits for any more: a cancel's reply, the status array.
        while let Ok(Some(_)) = self.client.cancel_client().receive_response() {}
        while let Ok(Some(_)) = self.client.receive_status() {}
        let r = self.running.as_mut()?;
        // A feedback message that cannot be decoded ends the take (the result decides); the
        // next poll takes the rest.
        while let Ok(Some(f)) = self.client.receive_feedback(r.goal_id) {
            r.feedback += 1;
            for (j, e) in f.error.positions.iter().enumerate() {
                if e.is_finite() && r.worst.as_ref().is_none_or(|(w, _)| e.abs() > *w) {
                    let name = f.joint_names.get(j).cloned().unwrap_or_default();
                    r.worst = Some((e.abs(), clip(&name).to_string()));
                }
            }
        }
        match r.stage {
            Stage::Sent(req) => match self.client.receive_goal_response(req) {
                Ok(Some(a)) if a.accepted => match self.client.request_result(r.goal_id) {
                    Ok(rq) => {
                        r.stage = Stage::Running(rq);
                        r.deadline = now + r.length + self.timeout;
                        None
                    }
                    Err(e) => {
                        let why = format!(
                            "accepted, but the result request could not be sent: {}",
                            clip(&format!("{e:?}"))
                        );
                        self.end(execution::FAILED, why)
                    }
                },
                Ok(Some(_)) => {
                    let why = format!("{} rejected the goal", self.action);
                    self.end(execution::GOAL_REJECTED, why)
                }
                Ok(None) if now >= r.deadline => {
                    let why = format!(
                        "{} did not answer the goal within {:.2} s (is the controller running?)",
                        self.action,
                        self.timeout.as_secs_f64()
                    );
                    let id = r.goal_id;
                    self.time_out(id, why)
                }
                Ok(None) => None,
                Err(e) => self.undecodable("answer to the goal", &e.to_string()),
            },
            Stage::Running(rq) => match self.client.receive_result(rq) {
                Ok(Some((status, res))) => {
                    let (code, why) = self.outcome(status, &res);
                    let r = self.running.as_mut()?;
                    r.result.error_code = res.error_code;
                    r.result.error_string = res.error_string;
                    self.end(code, why)
                }
                Ok(None) if now >= r.deadline => {
                    let why = format!(
                        "{} accepted the goal but gave no result within the trajectory's {:.2} s \
                         + {:.2} s; cancel requested",
                        self.action,
                        r.length.as_secs_f64(),
                        self.timeout.as_secs_f64()
                    );
                    let id = r.goal_id;
                    self.time_out(id, why)
                }
                Ok(None) => None,
                Err(e) => self.undecodable("result", &e.to_string()),
            },
        }
    }

    /// The execution code and the node's words for a result the server gave.
    fn outcome(&self, status: GoalStatusEnum, res: &FollowJointTrajectoryResult) -> (u8, String) {
        let code = format!(
            "error_code {} ({})",
            res.error_code,
            error_code_name(res.error_code)
        );
        match status {
            GoalStatusEnum::Succeeded if res.error_code == error_code::SUCCESSFUL => (
                execution::SUCCEEDED,
                format!("{} executed the motion", self.action),
            ),
            GoalStatusEnum::Canceled => (
                execution::CANCELED,
                format!("{} cancelled the goal ({code})", self.action),
            ),
            s => (
                execution::ABORTED,
                format!("{} ended the goal {s:?}, {code}", self.action),
            ),
        }
    }

    /// Ends the running goal with `code` and `why`, and returns its result.
    /// The server was given its time: ask it to cancel, and end the motion as timed out.
    fn time_out(&mut self, id: GoalId, why: String) -> Option<GoalResult> {
        let _ = self.client.cancel_goal(id);
        self.end(execution::TIMED_OUT, why)
    }

    /// The server's `what` could not be read: end the motion as failed.
    fn undecodable(&mut self, what: &str, error: &str) -> Option<GoalResult> {
        let why = format!("cannot decode {}'s {what}: {}", self.action, clip(error));
        self.end(execution::FAILED, why)
    }

    fn end(&mut self, code: u8, why: String) -> Option<GoalResult> {
        let r = self.running.take()?;
        let mut result = finish(r, code);
        result.execution_reason = why;
        Some(result)
    }
}

/// The result of a goal that ran, with its feedback told.
fn finish(r: Running, code: u8) -> GoalResult {
    let mut result = r.result;
    result.execution = code;
    result.feedback_count = r.feedback;
    if let Some((e, joint)) = r.worst {
        result.largest_error = e;
        result.largest_error_joint = joint;
    }
    result
}
