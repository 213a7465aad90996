//! The ROS 2 node's planner without DDS: messages in, trajectories out, bad fields named.
#![cfg(feature = "ros2")]

use bodyschema::body::Body;
use bodyschema::ros2::msg::{self, Header, JointState, PointStamped, PoseStamped, Time};
use bodyschema::ros2::{Planner, Rejected};

fn header(frame: &str) -> Header {
    Header {
        stamp: Time::new(7, 42),
        frame_id: frame.into(),
    }
}

fn body() -> Body {
    Body::builtin("icub")
        .chain("right_arm_torso")
        .exact()
        .build()
        .unwrap()
}

#[test]
fn a_goal_becomes_a_trajectory_from_the_heard_posture() {
    let b = body();
    let mut p = Planner::new(&b, "root_link", 100.0);
    let q: Vec<f64> = b.random_postures(1, 4).remove(0);
    let mut names: Vec<String> = b.joint_names().iter().map(|s| s.to_string()).collect();
    let mut pos = q.clone();
    // A whole robot's state: other joints are ignored.
    names.push("l_elbow".into());
    pos.push(0.3);
    let js = JointState {
        header: header(""),
        name: names,
        position: pos,
        velocity: vec![],
        effort: vec![],
    };
    assert_eq!(p.joint_state(&js), Ok(b.dof()));
    assert_eq!(p.posture(), q.as_slice());
    let target = b.fk(&b.random_postures(1, 5)[0]).unwrap()[0];
    let t = p
        .goal(&PointStamped {
            header: header("root_link"),
            point: msg::Point {
                x: target[0],
                y: target[1],
                z: target[2],
            },
        })
        .unwrap();
    assert_eq!(t.header.stamp, Time::new(7, 42));
    assert_eq!(t.joint_names.len(), b.dof());
    assert!(t.points.len() >= 100);
    let first = &t.points[0].positions;
    let last = &t.points.last().unwrap().positions;
    for (a, b) in first.iter().zip(&q) {
        assert!((a - b).abs() < 1e-9);
    }
    let x = b.true_fk(last).unwrap()[0];
    let miss = (0..3)
        .map(|k| (x[k] - target[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(miss < 1e-3, "{miss} m");
    let times: Vec<i64> = t
        .points
        .iter()
        .map(|p| p.time_from_start.to_nanos())
        .collect();
    assert!(times.windows(2).all(|w| w[0] < w[1]));
    assert_eq!(*times.last().unwrap(), 1_000_000_000);
    // Velocities agree with the positions' slope.
    let k = t.points.len() / 2;
    let dt = (times[k + 1] - times[k - 1]) as f64 * 1e-9;
    for j in 0..b.dof() {
        let slope = (t.points[k + 1].positions[j] - t.points[k - 1].positions[j]) / dt;
        assert!((t.points[k].velocities[j] - slope).abs() < 1e-9);
    }
}

#[test]
fn bad_messages_name_their_field() {
    let b = body();
    let mut p = Planner::new(&b, "root_link", 100.0);
    let names: Vec<String> = b.joint_names().iter().map(|s| s.to_string()).collect();
    let state = |name: Vec<String>, position: Vec<f64>| JointState {
        header: header(""),
        name,
        position,
        velocity: vec![],
        effort: vec![],
    };
    let field = |r: Result<usize, Rejected>| r.unwrap_err().field;
    assert_eq!(
        field(p.joint_state(&state(vec!["x".into()], vec![0.0]))),
        "name"
    );
    assert_eq!(
        field(p.joint_state(&state(names.clone(), vec![0.0]))),
        "position"
    );
    let mut nan = b.start().to_vec();
    nan[3] = f64::NAN;
    assert_eq!(
        field(p.joint_state(&state(names.clone(), nan))),
        "position[3]"
    );
    let mut far = b.start().to_vec();
    far[0] = 9.0;
    assert_eq!(
        field(p.joint_state(&state(names.clone(), far))),
        "position[0]"
    );
    let twice = vec![names[0].clone(), names[0].clone()];
    assert_eq!(
        field(p.joint_state(&state(twice, vec![0.0, 0.0]))),
        "name[1]"
    );
    assert!(!p.heard());
    assert_eq!(p.posture(), b.start());

    let goal = |frame: &str, x: f64| PointStamped {
        header: header(frame),
        point: msg::Point { x, y: 0.1, z: 0.05 },
    };
    assert_eq!(
        p.goal(&goal("map", -0.3)).unwrap_err().field,
        "header.frame_id"
    );
    assert_eq!(p.goal(&goal("", f64::NAN)).unwrap_err().field, "point.x");
    assert_eq!(p.goal(&goal("", 5.0)).unwrap_err().field, "point");
    let pose = PoseStamped {
        header: header(""),
        pose: msg::Pose {
            position: msg::Point {
                x: -0.3,
                y: 0.1,
                z: 0.05,
            },
            orientation: msg::Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            },
        },
    };
    // This body was not built for pose goals.
    assert_eq!(p.pose_goal(&pose).unwrap_err().field, "pose");
}

#[test]
fn a_pose_goal_meets_position_and_orientation() {
    let b = Body::builtin("icub")
        .chain("right_arm_torso")
        .exact()
        .pose_goals(0.1)
        .build()
        .unwrap();
    let p = Planner::new(&b, "root_link", 100.0);
    // The pose of a reachable posture, by its markers.
    let x = b.fk(&b.random_postures(1, 12)[0]).unwrap();
    let axis = |k: usize| nalgebra::Vector3::from(x[k]) - nalgebra::Vector3::from(x[0]);
    let r = nalgebra::Matrix3::from_columns(&[axis(1), axis(2), axis(3)]) / 0.1;
    let q = nalgebra::UnitQuaternion::from_matrix(&r);
    let goal = PoseStamped {
        header: header("root_link"),
        pose: msg::Pose {
            position: msg::Point {
                x: x[0][0],
                y: x[0][1],
                z: x[0][2],
            },
            orientation: msg::Quaternion {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            },
        },
    };
    let t = p.pose_goal(&goal).unwrap();
    let end = &t.points.last().unwrap().positions;
    let y = b.true_fk(end).unwrap();
    let miss = (0..3)
        .map(|k| (y[0][k] - x[0][k]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(miss < 1e-3, "{miss} m");
    for k in 1..4 {
        let d = (0..3)
            .map(|c| (y[k][c] - x[k][c]).powi(2))
            .sum::<f64>()
            .sqrt();
        // 1 mm over a 0.1 m lever is about 0.6°.
        assert!(d < 2e-3, "marker {k} {d} m");
    }
}

#[test]
fn a_peers_text_in_a_refusal_is_clipped() {
    // A 1 MB frame_id and a million-character joint name are echoed by their first 200 bytes.
    let b = body();
    let mut p = Planner::new(&b, "root_link", 100.0);
    let huge = "f\n".repeat(500_000);
    let goal = PointStamped {
        header: header(&huge),
        point: msg::Point {
            x: -0.3,
            y: 0.1,
            z: 0.05,
        },
    };
    let r = p.goal(&goal).unwrap_err();
    assert_eq!(r.field, "header.frame_id");
    assert!(r.message.len() < 400, "{} bytes", r.message.len());
    assert!(r.message.contains("1000000 bytes in all"), "{}", r.message);
    assert!(
        !r.message.contains('\n'),
        "a peer's newline forges a log line"
    );
    let js = JointState {
        header: header(""),
        name: vec!["n".repeat(1_000_000)],
        position: vec![0.0],
        velocity: vec![],
        effort: vec![],
    };
    let r = p.joint_state(&js).unwrap_err();
    assert_eq!(r.field, "name");
    assert!(r.message.len() < 600, "{} bytes", r.message.len());
}

#[test]
fn each_refusal_has_its_plan_code() {
    use bodyschema::ros2::result::plan;
    let b = body();
    let p = Planner::new(&b, "root_link", 100.0);
    let goal = |frame: &str, t: [f64; 3]| PointStamped {
        header: header(frame),
        point: msg::Point {
            x: t[0],
            y: t[1],
            z: t[2],
        },
    };
    let reachable = b.fk(&b.random_postures(1, 6)[0]).unwrap()[0];
    assert!(p.plan_goal(&goal("", reachable)).is_ok());
    let code = |g: &PointStamped| p.plan_goal(g).unwrap_err();
    let (c, r) = code(&goal("map", reachable));
    assert_eq!((c, r.field.as_str()), (plan::REJECTED, "header.frame_id"));
    let (c, r) = code(&goal("", [f64::INFINITY, 0.0, 0.0]));
    assert_eq!((c, r.field.as_str()), (plan::REJECTED, "point.x"));
    let (c, r) = code(&goal("", [5.0, 0.0, 0.0]));
    assert_eq!((c, r.field.as_str()), (plan::UNREACHABLE, "point"));
    assert!(r.message.contains("out of reach"), "{r}");
}

#[test]
fn a_schema_never_plans_a_goal_outside_its_learnt_volume() {
    use bodyschema::ros2::result::plan;
    use bodyschema::schema::eval::MARGIN_MM;
    use bodyschema::schema::shipped;
    // The paper's MLP, shipped: it knows the arm only in the volume it was learnt in.
    let b = Body::builtin("icub")
        .chain("right_arm_torso")
        .schema(shipped::load(shipped::ICUB_MLP).unwrap())
        .build()
        .unwrap();
    let (lo, hi) = b.trusted_box_m().expect("a learnt schema has a volume");
    let p = Planner::new(&b, "root_link", 100.0);
    // Goals the real arm reaches, pushed out along each axis past the volume's faces and the
    // margin the node grants around them.
    let mut outside = 0;
    let mut codes = Vec::new();
    for q in b.random_postures(12, 7) {
        let x = b.true_fk(&q).unwrap()[0];
        for k in 0..3 {
            for (face, dir) in [(lo[k], -1.0), (hi[k], 1.0)] {
                let mut t = x;
                t[k] = face + dir * (MARGIN_MM * 1e-3 + 0.02);
                let g = PointStamped {
                    header: header(""),
                    point: msg::Point {
                        x: t[0],
                        y: t[1],
                        z: t[2],
                    },
                };
                let r = p.plan_goal(&g);
                assert!(r.is_err(), "{t:?} outside the volume was planned");
                let (c, why) = r.unwrap_err();
                assert!(
                    c == plan::UNREACHABLE || c == plan::OUTSIDE_LEARNT_VOLUME,
                    "{t:?}: {c} {why}"
                );
                outside += usize::from(c == plan::OUTSIDE_LEARNT_VOLUME);
                codes.push(c);
            }
        }
    }
    // Some of them the schema thinks it reaches: those are the ones said to be outside.
    assert!(
        outside > 0,
        "none answered OUTSIDE_LEARNT_VOLUME: {codes:?}"
    );
}

#[test]
fn a_goal_the_schema_is_unsure_of_is_planned_and_answered_unsure_with_its_expected_error() {
    use bodyschema::body::RelaxParams;
    use bodyschema::ros2::result::{GoalResult, plan};
    let (mut b, _) = crate::looks::learnt_from_few_looks();
    let q0 = [0.3, -0.4, 1.1, 0.2, -0.7, 0.5];
    let goal_of = |b: &Body| {
        let target = b.fk(&q0).unwrap()[0];
        PointStamped {
            header: header(""),
            point: msg::Point {
                x: target[0],
                y: target[1],
                z: target[2],
            },
        }
    };
    let answer = |b: &Body| {
        let goal = goal_of(b);
        let p = Planner::new(b, "root", 100.0);
        let planned = p.plan_goal(&goal);
        let r = GoalResult::of_plan("/bodyschema/goal", &goal.header, "root", &planned);
        (planned.expect("planned").sureness, r)
    };
    b.set_relax_params(RelaxParams {
        reach_tolerance_mm: 0.05,
        ..RelaxParams::default()
    })
    .unwrap();
    let (sure, r) = answer(&b);
    let e = sure.expect("a posterior");
    assert_eq!(r.plan, plan::UNSURE, "{r:?}");
    assert!(r.field.is_empty() && r.reason.contains("unsure"), "{r:?}");
    assert_eq!(r.expected_error_95, e.p95_mm * 1e-3);
    assert_eq!(r.expected_error, e.sigma_mm * 1e-3);
    assert!((r.tolerance - 0.05e-3).abs() < 1e-15, "{r:?}");
    b.set_relax_params(RelaxParams {
        reach_tolerance_mm: 50.0,
        ..RelaxParams::default()
    })
    .unwrap();
    let (_, r) = answer(&b);
    assert_eq!(r.plan, plan::REACHED, "{r:?}");
    assert!(r.reason.is_empty() && r.expected_error_95 > 0.0, "{r:?}");
    // Without a posterior (the exact body): reached, the figures NaN.
    let exact = Body::of_chain(b.chain()).exact().build().unwrap();
    let (none, r) = answer(&exact);
    assert!(none.is_none() && r.plan == plan::REACHED, "{r:?}");
    assert!(r.expected_error_95.is_nan() && r.tolerance.is_nan());
}
