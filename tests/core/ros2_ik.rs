//! The node's IK service without DDS: GetPositionIK requests in, MoveIt's error codes and
//! solutions out, the field at fault named.
#![cfg(feature = "ros2")]

use std::time::Duration as StdDuration;

use bodyschema::body::Body;
use bodyschema::ros2::Planner;
use bodyschema::ros2::ik::IkAnswer;
use bodyschema::ros2::msg::{
    Constraints, Duration, Header, JointConstraint, JointState, MultiDofJointState, Point, Pose,
    PoseStamped, PositionIkRequest, Quaternion, RobotState, Time, error_code as code,
};

fn header(frame: &str) -> Header {
    Header {
        stamp: Time::new(3, 9),
        frame_id: frame.into(),
    }
}

fn body(pose: bool) -> Body {
    let b = Body::builtin("icub").chain("right_arm_torso").exact();
    if pose { b.pose_goals(0.1) } else { b }.build().unwrap()
}

/// A request for the hand at `position` turned by `xyzw`, seeded with `seed` (the body's
/// joints in order).
fn request(b: &Body, position: [f64; 3], xyzw: [f64; 4], seed: &[f64]) -> PositionIkRequest {
    let joints = JointState {
        header: header(""),
        name: b.joint_names().iter().map(|s| s.to_string()).collect(),
        position: seed.to_vec(),
        velocity: vec![],
        effort: vec![],
    };
    PositionIkRequest {
        group_name: "arm".into(),
        robot_state: RobotState {
            joint_state: joints,
            multi_dof_joint_state: MultiDofJointState {
                header: header(""),
                joint_names: vec![],
                transforms: vec![],
                twist: vec![],
                wrench: vec![],
            },
            attached_collision_objects: vec![],
            is_diff: false,
        },
        constraints: Constraints {
            name: String::new(),
            joint_constraints: vec![],
            position_constraints: vec![],
            orientation_constraints: vec![],
            visibility_constraints: vec![],
        },
        avoid_collisions: false,
        ik_link_name: String::new(),
        pose_stamped: PoseStamped {
            header: header("root_link"),
            pose: Pose {
                position: Point {
                    x: position[0],
                    y: position[1],
                    z: position[2],
                },
                orientation: Quaternion {
                    x: xyzw[0],
                    y: xyzw[1],
                    z: xyzw[2],
                    w: xyzw[3],
                },
            },
        },
        ik_link_names: vec![],
        pose_stamped_vector: vec![],
        timeout: Duration::zero(),
    }
}

/// The hand's pose at `q` by its markers: position and quaternion (x, y, z, w).
fn hand_pose(b: &Body, q: &[f64]) -> ([f64; 3], [f64; 4]) {
    let x = b.fk(q).unwrap();
    let axis = |k: usize| nalgebra::Vector3::from(x[k]) - nalgebra::Vector3::from(x[0]);
    let r = nalgebra::Matrix3::from_columns(&[axis(1), axis(2), axis(3)]) / 0.1;
    let o = nalgebra::UnitQuaternion::from_matrix(&r);
    (x[0], [o.i, o.j, o.k, o.w])
}

fn near(b: &Body, q: &[f64]) -> Vec<f64> {
    q.iter()
        .zip(b.limits())
        .map(|(v, (lo, hi))| (v + 0.1).clamp(lo, hi))
        .collect()
}

fn refused(a: &IkAnswer, val: i32, field: &str) {
    assert_eq!(a.response.error_code.val, val, "{}", a.line);
    assert_eq!(a.field, field, "{}", a.line);
    assert!(
        a.response.error_code.message.starts_with(field),
        "{}",
        a.response.error_code.message
    );
    assert!(a.response.solution.joint_state.position.is_empty());
}

const T: StdDuration = StdDuration::from_secs(1);

#[test]
fn a_pose_goal_is_solved_from_its_seed_to_the_pose_tolerance() {
    let b = body(true);
    let p = Planner::new(&b, "root_link", 100.0);
    let q = b.random_postures(1, 51).remove(0);
    let (pos, xyzw) = hand_pose(&b, &q);
    let a = p.ik(&request(&b, pos, xyzw, &near(&b, &q)), T);
    assert_eq!(a.response.error_code.val, code::SUCCESS, "{}", a.line);
    let s = &a.response.solution.joint_state;
    assert_eq!(s.header.stamp, Time::new(3, 9));
    assert_eq!(s.header.frame_id, "root_link");
    let x = b.fk(&s.position).unwrap()[0];
    let miss = (0..3).map(|k| (x[k] - pos[k]).powi(2)).sum::<f64>().sqrt();
    assert!(miss <= 1e-5, "{miss:e} m");
    let o =
        bodyschema::body::Orientation::quaternion([xyzw[3], xyzw[0], xyzw[1], xyzw[2]]).unwrap();
    assert!(b.pose_errors_rad(&o, &s.position).unwrap().0 <= 1e-5);
    assert!(a.line.contains("position") && a.line.contains("orientation"));
}

#[test]
fn a_body_without_pose_goals_solves_the_position() {
    let b = body(false);
    let p = Planner::new(&b, "root_link", 100.0);
    let q = b.random_postures(1, 52).remove(0);
    let pos = b.fk(&q).unwrap()[0];
    // The orientation is not used: even a zero quaternion is taken.
    let mut r = request(&b, pos, [0.0; 4], &near(&b, &q));
    r.ik_link_name = b.point_names()[0].into();
    let a = p.ik(&r, T);
    assert_eq!(a.response.error_code.val, code::SUCCESS, "{}", a.line);
    let x = b.fk(&a.response.solution.joint_state.position).unwrap()[0];
    let miss = (0..3).map(|k| (x[k] - pos[k]).powi(2)).sum::<f64>().sqrt();
    assert!(
        miss <= b.relax_params().reach_tolerance_mm * 1e-3,
        "{miss:e} m"
    );
    assert!(!a.line.contains("orientation"), "{}", a.line);
}

#[test]
fn every_bad_request_gets_its_code_and_field() {
    let b = body(true);
    let p = Planner::new(&b, "root_link", 100.0);
    let q = b.random_postures(1, 53).remove(0);
    let (pos, xyzw) = hand_pose(&b, &q);
    let good = request(&b, pos, xyzw, &q);
    let with = |f: &dyn Fn(&mut PositionIkRequest)| {
        let mut r = good.clone();
        f(&mut r);
        p.ik(&r, T)
    };
    let (lo, _) = b.limits()[2];
    refused(
        &with(&|r| r.robot_state.joint_state.position[2] = lo - 0.1),
        code::INVALID_ROBOT_STATE,
        "ik_request.robot_state.joint_state.position[2]",
    );
    refused(
        &with(&|r| {
            r.robot_state.joint_state.position.pop();
        }),
        code::INVALID_ROBOT_STATE,
        "ik_request.robot_state.joint_state.position",
    );
    refused(
        &with(&|r| r.pose_stamped.header.frame_id = "map".into()),
        code::FRAME_TRANSFORM_FAILURE,
        "ik_request.pose_stamped.header.frame_id",
    );
    refused(
        &with(&|r| r.ik_link_name = "l_hand".into()),
        code::INVALID_LINK_NAME,
        "ik_request.ik_link_name",
    );
    refused(
        &with(&|r| r.avoid_collisions = true),
        code::COLLISION_CHECKING_UNAVAILABLE,
        "ik_request.avoid_collisions",
    );
    refused(
        &with(&|r| {
            r.constraints.joint_constraints.push(JointConstraint {
                joint_name: "r_elbow".into(),
                position: 0.5,
                tolerance_above: 0.1,
                tolerance_below: 0.1,
                weight: 1.0,
            })
        }),
        code::INVALID_GOAL_CONSTRAINTS,
        "ik_request.constraints.joint_constraints",
    );
    refused(
        &with(&|r| r.pose_stamped.pose.position.y = f64::NAN),
        code::FAILURE,
        "ik_request.pose_stamped.pose.position.y",
    );
    refused(
        &with(&|r| {
            r.pose_stamped.pose.orientation = Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 0.0,
            }
        }),
        code::FAILURE,
        "ik_request.pose_stamped.pose.orientation",
    );
    refused(
        &with(&|r| r.timeout = Duration::from_nanos(-1)),
        code::FAILURE,
        "ik_request.timeout",
    );
    refused(
        &with(&|r| r.pose_stamped.pose.position.x = 2.0),
        code::NO_IK_SOLUTION,
        "ik_request.pose_stamped",
    );
    // One goal in the vector, its link named there; two goals are more than one tip.
    refused(
        &with(&|r| {
            r.pose_stamped_vector = vec![r.pose_stamped.clone()];
            r.ik_link_names = vec!["l_hand".into()];
        }),
        code::INVALID_LINK_NAME,
        "ik_request.ik_link_names[0]",
    );
    refused(
        &with(&|r| r.pose_stamped_vector = vec![r.pose_stamped.clone(); 2]),
        code::FAILURE,
        "ik_request.pose_stamped_vector",
    );
    refused(
        &with(&|r| {
            let mut g = r.pose_stamped.clone();
            g.header.frame_id = "map".into();
            r.pose_stamped_vector = vec![g];
        }),
        code::FRAME_TRANSFORM_FAILURE,
        "ik_request.pose_stamped_vector[0].header.frame_id",
    );
    let one = with(&|r| {
        r.pose_stamped_vector = vec![r.pose_stamped.clone()];
        r.pose_stamped.header.frame_id = "ignored when the vector has the goal".into();
    });
    assert_eq!(one.response.error_code.val, code::SUCCESS, "{}", one.line);
}

#[test]
fn a_goal_not_reached_before_the_timeout_is_timed_out() {
    let b = body(true);
    let p = Planner::new(&b, "root_link", 100.0);
    // Out of reach: the restarts would run on, but the timeout has passed.
    let mut r = request(&b, [2.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], b.start());
    r.timeout = Duration::from_nanos(1);
    refused(&p.ik(&r, T), code::TIMED_OUT, "ik_request.timeout");
}
