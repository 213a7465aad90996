//! MoveIt's IK service, moveit_msgs/srv/GetPositionIK at `/compute_ik`: the goal reached from
//! the request's seed by the body's own reach. Every request is answered: a solution, or a
//! MoveIt error code with the field at fault and why in `error_code.message`.

use std::time::{Duration as StdDuration, Instant};

use super::msg::{
    GetPositionIkResponse, Header, JointState, MoveItErrorCodes, MultiDofJointState, PoseStamped,
    PositionIkRequest, RobotState, Time, error_code as code,
};
use super::{Planner, Rejected, clip, pose_goal_of, rejected};
use crate::body::{PointGoals, Tuning};
use crate::error::Error;

/// One IK request's answer: the reply, and what the node logs about it.
#[derive(Debug, Clone)]
pub struct IkAnswer {
    /// The reply sent to the client.
    pub response: GetPositionIkResponse,
    /// The request field at fault, or `solution` for a solved one.
    pub field: String,
    /// The line the node logs.
    pub line: String,
}

/// A solved request: the joints, and the hand's errors by the body model's FK at them.
struct Solved {
    q: Vec<f64>,
    position_m: f64,
    orientation_rad: Option<f64>,
}

/// A request answered with a MoveIt error code.
struct Refused {
    code: i32,
    why: Rejected,
}

fn refused(code: i32, field: impl Into<String>, message: impl Into<String>) -> Refused {
    Refused {
        code,
        why: rejected(field, message),
    }
}

/// The name MoveIt gives an error code, for the log.
fn code_name(c: i32) -> &'static str {
    match c {
        code::SUCCESS => "SUCCESS",
        code::TIMED_OUT => "TIMED_OUT",
        code::INVALID_GOAL_CONSTRAINTS => "INVALID_GOAL_CONSTRAINTS",
        code::INVALID_ROBOT_STATE => "INVALID_ROBOT_STATE",
        code::INVALID_LINK_NAME => "INVALID_LINK_NAME",
        code::FRAME_TRANSFORM_FAILURE => "FRAME_TRANSFORM_FAILURE",
        code::COLLISION_CHECKING_UNAVAILABLE => "COLLISION_CHECKING_UNAVAILABLE",
        code::NO_IK_SOLUTION => "NO_IK_SOLUTION",
        _ => "FAILURE",
    }
}

const SOURCE: &str = "bodyschema";

impl Planner<'_> {
    /// Answers an IK request: the goal (`pose_stamped`, or the one goal of
    /// `pose_stamped_vector`) reached from the seed (the request's joint state over the last
    /// posture heard), within the request's `timeout` (zero: `default_timeout`). A body built
    /// with pose goals reaches the pose; one without reaches its position only.
    pub fn ik(&self, r: &PositionIkRequest, default_timeout: StdDuration) -> IkAnswer {
        let t0 = Instant::now();
        let goal = match one_goal(r) {
            Ok(g) => g,
            Err(e) => return self.refusal(e, Time::ZERO),
        };
        match self.solve(r, &goal, t0, default_timeout) {
            Ok(s) => {
                let ms = t0.elapsed().as_secs_f64() * 1e3;
                let orientation = s
                    .orientation_rad
                    .map_or(String::new(), |o| format!(", orientation {o:.1e} rad"));
                let line = format!(
                    "/compute_ik: solved in {ms:.2} ms (group '{}'): by FK at the solution, \
                     position {:.1e} m{orientation}",
                    clip(&r.group_name),
                    s.position_m
                );
                IkAnswer {
                    response: GetPositionIkResponse {
                        solution: self.robot_state(&goal.pose.header, s.q),
                        error_code: MoveItErrorCodes {
                            val: code::SUCCESS,
                            message: String::new(),
                            source: SOURCE.into(),
                        },
                    },
                    field: "solution".into(),
                    line,
                }
            }
            Err(e) => self.refusal(e, goal.pose.header.stamp),
        }
    }

    fn refusal(&self, e: Refused, stamp: Time) -> IkAnswer {
        let line = format!("/compute_ik: {} ({}): {}", code_name(e.code), e.code, e.why);
        let header = Header {
            stamp,
            frame_id: self.frame.clone(),
        };
        IkAnswer {
            response: GetPositionIkResponse {
                solution: robot_state(&header, Vec::new(), Vec::new()),
                error_code: MoveItErrorCodes {
                    val: e.code,
                    message: e.why.to_string(),
                    source: SOURCE.into(),
                },
            },
            field: e.why.field,
            line,
        }
    }

    fn solve(
        &self,
        r: &PositionIkRequest,
        goal: &Goal,
        t0: Instant,
        default_timeout: StdDuration,
    ) -> Result<Solved, Refused> {
        self.check_request(r)?;
        let hand = (self.body.pose_hand())
            .unwrap_or(self.body.point_names()[0])
            .to_string();
        if !(goal.link.is_empty() || goal.link == hand) {
            return Err(refused(
                code::INVALID_LINK_NAME,
                goal.link_field,
                format!(
                    "'{}' is not the link this chain reaches with ('{hand}'; empty means it)",
                    clip(goal.link)
                ),
            ));
        }
        self.check_frame(&goal.pose.header).map_err(|e| {
            refused(
                code::FRAME_TRANSFORM_FAILURE,
                format!("{}.{}", goal.field, e.field),
                e.message,
            )
        })?;
        let deadline = t0 + timeout_of(r, default_timeout)?;
        let (seed, _) = self.merged(&r.robot_state.joint_state).map_err(|e| {
            refused(
                code::INVALID_ROBOT_STATE,
                format!("ik_request.robot_state.joint_state.{}", e.field),
                e.message,
            )
        })?;
        let tuning = Tuning {
            deadline: Some(deadline),
            ..Tuning::default()
        };
        if self.body.pose_hand().is_some() {
            self.solve_pose(goal, &seed, &tuning, &hand)
        } else {
            self.solve_point(goal, &seed, &tuning, &hand)
        }
    }

    /// What the node cannot do: collision checks and constraints.
    fn check_request(&self, r: &PositionIkRequest) -> Result<(), Refused> {
        if r.avoid_collisions {
            return Err(refused(
                code::COLLISION_CHECKING_UNAVAILABLE,
                "ik_request.avoid_collisions",
                "the node has no collision model: ask with avoid_collisions false",
            ));
        }
        let c = &r.constraints;
        for (field, n) in [
            ("joint_constraints", c.joint_constraints.len()),
            ("position_constraints", c.position_constraints.len()),
            ("orientation_constraints", c.orientation_constraints.len()),
            ("visibility_constraints", c.visibility_constraints.len()),
        ] {
            if n > 0 {
                return Err(refused(
                    code::INVALID_GOAL_CONSTRAINTS,
                    format!("ik_request.constraints.{field}"),
                    format!("{n} given: the node keeps no constraints"),
                ));
            }
        }
        Ok(())
    }

    fn solve_pose(
        &self,
        goal: &Goal,
        seed: &[f64],
        tuning: &Tuning,
        hand: &str,
    ) -> Result<Solved, Refused> {
        let g = pose_goal_of(&goal.pose.pose).map_err(|e| {
            let field = format!("{}.{}", goal.field, e.field);
            refused(code::FAILURE, field, e.message)
        })?;
        let r = self
            .body
            .reach_pose_tuned(std::slice::from_ref(&g), seed, tuning)
            .map_err(|e| reach_error(e, goal.field))?
            .pop()
            .ok_or_else(|| refused(code::FAILURE, goal.field, "no reach"))?;
        if !r.reach.reached() {
            return Err(unreached(
                tuning,
                goal.field,
                format!(
                    "the body's best is {:.2} mm and {:.3}° away",
                    r.reach.residual_m * 1e3,
                    r.orientation_error_rad.to_degrees()
                ),
            ));
        }
        let position_m = self.fk_miss(&r.reach.q, hand, g.position_m)?;
        let (o, _) = self
            .body
            .pose_errors_rad(&g.orientation, &r.reach.q)
            .map_err(|e| reach_error(e, goal.field))?;
        Ok(Solved {
            q: r.reach.q,
            position_m,
            orientation_rad: Some(o),
        })
    }

    fn solve_point(
        &self,
        goal: &Goal,
        seed: &[f64],
        tuning: &Tuning,
        hand: &str,
    ) -> Result<Solved, Refused> {
        let p = goal.pose.pose.position;
        let field = format!("{}.pose.position", goal.field);
        let target = [p.x, p.y, p.z];
        if let Some(k) = target.iter().position(|v| !v.is_finite()) {
            return Err(refused(
                code::FAILURE,
                format!("{field}.{}", ["x", "y", "z"][k]),
                format!("{} is not finite", target[k]),
            ));
        }
        if let Some((lo, hi)) = self.body.trusted_box_m()
            && (0..3).any(|k| target[k] < lo[k] || target[k] > hi[k])
        {
            return Err(refused(
                code::NO_IK_SOLUTION,
                field.clone(),
                "outside the volume the schema was learnt in (it would extrapolate)",
            ));
        }
        let goals = PointGoals::new(&[hand], &[vec![target]])
            .map_err(|e| refused(code::FAILURE, field.clone(), e.to_string()))?;
        let r = self
            .body
            .reach_points_tuned(&goals, seed, tuning)
            .map_err(|e| reach_error(e, goal.field))?
            .pop()
            .ok_or_else(|| refused(code::FAILURE, goal.field, "no reach"))?;
        if !r.reached() {
            return Err(unreached(
                tuning,
                &field,
                format!("the body's best is {:.2} mm away", r.residual_m * 1e3),
            ));
        }
        let position_m = self.fk_miss(&r.q, hand, target)?;
        Ok(Solved {
            q: r.q,
            position_m,
            orientation_rad: None,
        })
    }

    /// How far the body model's FK puts `point` at `q` from `target` (m).
    fn fk_miss(&self, q: &[f64], point: &str, target: [f64; 3]) -> Result<f64, Refused> {
        let k = self
            .body
            .point_names()
            .iter()
            .position(|p| *p == point)
            .unwrap_or(0);
        let x = self.body.fk(q).map_err(|e| reach_error(e, "solution"))?[k];
        Ok((0..3)
            .map(|a| (x[a] - target[a]).powi(2))
            .sum::<f64>()
            .sqrt())
    }

    fn robot_state(&self, goal: &Header, q: Vec<f64>) -> RobotState {
        let header = Header {
            stamp: goal.stamp,
            frame_id: self.frame.clone(),
        };
        let names = self
            .body
            .joint_names()
            .into_iter()
            .map(String::from)
            .collect();
        robot_state(&header, names, q)
    }
}

/// A request's one goal, the link it is for, and the fields that hold them.
struct Goal<'a> {
    pose: &'a PoseStamped,
    field: &'static str,
    link: &'a str,
    link_field: &'static str,
}

/// The request's one goal: `pose_stamped` for `ik_link_name`, or the one goal of
/// `pose_stamped_vector` for `ik_link_names[0]` (else `ik_link_name`).
fn one_goal(r: &PositionIkRequest) -> Result<Goal<'_>, Refused> {
    let named = Goal {
        pose: &r.pose_stamped,
        field: "ik_request.pose_stamped",
        link: &r.ik_link_name,
        link_field: "ik_request.ik_link_name",
    };
    match (r.pose_stamped_vector.as_slice(), r.ik_link_names.as_slice()) {
        ([], _) => Ok(named),
        ([g], []) => Ok(Goal {
            pose: g,
            field: "ik_request.pose_stamped_vector[0]",
            ..named
        }),
        ([g], [l]) => Ok(Goal {
            pose: g,
            field: "ik_request.pose_stamped_vector[0]",
            link: l,
            link_field: "ik_request.ik_link_names[0]",
        }),
        ([_], more) => Err(refused(
            code::INVALID_LINK_NAME,
            "ik_request.ik_link_names",
            format!("{} links for one goal", more.len()),
        )),
        (more, _) => Err(refused(
            code::FAILURE,
            "ik_request.pose_stamped_vector",
            format!("{} goals: the node drives one tip", more.len()),
        )),
    }
}

/// The request's timeout (zero: the node's default), refused when negative or malformed.
fn timeout_of(r: &PositionIkRequest, default_timeout: StdDuration) -> Result<StdDuration, Refused> {
    let ns = r.timeout.to_nanos();
    if ns < 0 {
        return Err(refused(
            code::FAILURE,
            "ik_request.timeout",
            format!("{:.9} s: a timeout is ≥ 0", ns as f64 * 1e-9),
        ));
    }
    if ns == 0 {
        return Ok(default_timeout);
    }
    Ok(StdDuration::from_nanos(ns as u64))
}

/// A goal not reached: out of reach, or the timeout passed first (the restarts left untried
/// might have reached it).
fn unreached(t: &Tuning, field: &str, best: String) -> Refused {
    if t.deadline.is_some_and(|d| Instant::now() >= d) {
        refused(
            code::TIMED_OUT,
            "ik_request.timeout",
            format!("no solution before the timeout passed: {best}"),
        )
    } else {
        refused(code::NO_IK_SOLUTION, field, format!("out of reach: {best}"))
    }
}

/// A reach's error as the reply's code: the deadline passed, or a failure.
fn reach_error(e: Error, field: &str) -> Refused {
    match e {
        Error::DeadlinePassed => refused(
            code::TIMED_OUT,
            "ik_request.timeout",
            "the timeout passed before the reach ended",
        ),
        e => refused(code::FAILURE, field, e.to_string()),
    }
}

fn robot_state(header: &Header, name: Vec<String>, position: Vec<f64>) -> RobotState {
    RobotState {
        joint_state: JointState {
            header: header.clone(),
            name,
            position,
            velocity: Vec::new(),
            effort: Vec::new(),
        },
        multi_dof_joint_state: MultiDofJointState {
            header: header.clone(),
            joint_names: Vec::new(),
            transforms: Vec::new(),
            twist: Vec::new(),
            wrench: Vec::new(),
        },
        attached_collision_objects: Vec::new(),
        is_diff: false,
    }
}
