//! The front door: a body from a robot and its knowledge, in SI units.

use bodyschema::body::Body;

#[test]
fn fk_and_jacobian_are_the_description_s_in_metres() {
    let body = Body::builtin("staubli-tx90l").build().unwrap();
    assert_eq!(body.dof(), 6);
    let q = [0.3, -0.4, 1.1, 0.2, 0.6, -0.5];
    let x = body.fk(&q).unwrap();
    // The description's own forward kinematics, in metres.
    let chain = body.chain();
    let mut ws = chain.workspace();
    let mut want = vec![0.0; 3 * chain.n_points()];
    chain.positions(&mut ws, &q, &mut want).unwrap();
    assert!((0..3).all(|k| (x[0][k] - want[k]).abs() < 1e-12));
    assert_eq!(body.true_fk(&q).unwrap(), x);
    // The Jacobian (m/rad) against central differences.
    let j = body.jacobian(&q).unwrap();
    for c in 0..6 {
        let (mut a, mut b) = (q, q);
        a[c] += 1e-6;
        b[c] -= 1e-6;
        let (xa, xb) = (body.fk(&a).unwrap(), body.fk(&b).unwrap());
        for k in 0..3 {
            let fd = (xa[0][k] - xb[0][k]) / 2e-6;
            assert!(
                (j[(k, c)] - fd).abs() < 1e-6,
                "({k}, {c}): {} vs {fd}",
                j[(k, c)]
            );
        }
    }
}

#[test]
fn the_shipped_schema_reaches_where_the_true_hand_ends() {
    let body = Body::builtin("icub")
        .chain("right_arm_torso")
        .shipped()
        .build()
        .unwrap();
    // The schema's point only (the chain also names r_wrist): no trap.
    assert_eq!(body.point_names(), ["r_palm"]);
    let targets = [[-0.30, 0.10, 0.05], [-0.25, 0.15, 0.10], [-0.35, 0.05, 0.0]];
    let r = body.reach_many(&targets).unwrap();
    for (t, r) in targets.iter().zip(&r) {
        assert!(r.reached(), "{t:?}: {:?}", r.verdict);
        assert!(r.true_miss_m(*t) < 1e-3, "{t:?}: {} m", r.true_miss_m(*t));
        assert_eq!(r.q.len(), 10);
    }
}

/// The TX90L's shipped schema knows the elbow, the wrist and the tool centre point, in that
/// order: a goal pulls the chain's main effector (the TCP), not the schema's first point, and the
/// joints stay in the ranges it was babbled in (j1 within ±60°, j6 held at 0), where it is right.
#[test]
fn a_shipped_schema_listing_other_points_first_still_reaches_with_the_tool() {
    let body = Body::builtin("staubli-tx90l").shipped().build().unwrap();
    assert_eq!(body.point_names(), ["elbow", "wrist", "tcp"]);
    assert_eq!(body.goal_points(), ["tcp"]);
    let targets = [[0.6, 0.2, 0.7], [0.8, -0.3, 0.5], [0.5, 0.4, 1.0]];
    for (t, r) in targets.iter().zip(body.reach_many(&targets).unwrap()) {
        assert!(r.reached(), "{t:?}: {:?}", r.verdict);
        assert!(r.true_miss_m(*t) < 1e-3, "{t:?}: {} m", r.true_miss_m(*t));
        assert!(
            r.q[0].abs() <= 60f64.to_radians() + 1e-12 && r.q[5] == 0.0,
            "{:?}",
            r.q
        );
        let tcp = body.true_fk(&r.q).unwrap()[2];
        let d = (0..3).map(|k| (tcp[k] - t[k]).powi(2)).sum::<f64>().sqrt();
        assert!(d < 1e-3, "{t:?}: the true TCP is {d} m away");
    }
    let (reach, motion) = body.motion([0.6, 0.2, 0.7], 100.0).unwrap();
    assert!(reach.true_miss_m([0.6, 0.2, 0.7]) < 1e-3);
    assert!(!motion.is_empty());
}

#[test]
fn bad_bodies_and_targets_are_refused_naming_what_is_wrong() {
    let e = Body::builtin("ur5")
        .shipped()
        .build()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("ur5"), "{e}");
    let e = Body::builtin("staubli-rx130b")
        .shipped()
        .build()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("no schema is shipped"), "{e}");
    // The iCub's schema for the iCub v2.
    let e = Body::builtin("icub-v2")
        .chain("right_arm_torso")
        .schema(bodyschema::schema::shipped::load("icub-right_arm_torso-chain").unwrap())
        .build()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("icub-v2") && e.contains("'icub'"), "{e}");
    let body = Body::builtin("staubli-tx90l").build().unwrap();
    let e = body.reach([f64::NAN, 0.0, 0.5]).unwrap_err().to_string();
    assert!(e.contains("target 0"), "{e}");
    let e = Body::builtin("staubli-tx90l")
        .restarts(1_000_000_000)
        .build()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("restarts"), "{e}");
}

#[test]
fn a_urdf_body_reaches_with_its_description() {
    let body = Body::urdf(
        concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/urdf/ur5.urdf"),
        "base_link",
        "tool0",
    )
    .build()
    .unwrap();
    let t = [0.3, 0.2, 0.4];
    let r = body.reach(t).unwrap();
    assert!(r.reached() && r.true_miss_m(t) < 1e-3, "{r:?}");
}

#[test]
fn a_motion_starts_where_it_is_told_and_ends_at_its_reach() {
    let body = Body::builtin("icub")
        .chain("right_arm_torso")
        .exact()
        .build()
        .unwrap();
    let (lo, hi): (Vec<f64>, Vec<f64>) = body.limits().into_iter().unzip();
    let mut from_restart = 0;
    let starts = body.random_postures(10, 41);
    let goals = body.random_postures(10, 42);
    for (start, g) in starts.iter().zip(&goals) {
        let target = body.fk(g).unwrap()[0];
        let im = body.imagine(target, start, 100.0).unwrap();
        let (r, m) = (&im.reach, &im.motion);
        assert!(im.trusted, "an exact body is trusted everywhere");
        from_restart += usize::from(r.start.is_some());
        assert!(m.len() >= 101);
        assert_eq!(m.q_at(0), start.as_slice());
        assert_eq!(m.q_at(m.len() - 1), r.q.as_slice());
        assert!(m.t_s.windows(2).all(|w| w[0] < w[1]) && (m.t_s[m.len() - 1] - 1.0).abs() < 1e-12);
        for i in 0..m.len() {
            let q = m.q_at(i);
            assert!((0..q.len()).all(|j| q[j] >= lo[j] - 1e-12 && q[j] <= hi[j] + 1e-12));
            let x = body.fk(q).unwrap()[0];
            assert!((0..3).all(|k| (x[k] - m.point_at(i, 0)[k]).abs() < 1e-12));
        }
        if im.feasible() {
            assert!(r.true_miss_m(target) <= 1e-3, "{} m", r.true_miss_m(target));
        }
    }
    eprintln!("{from_restart} of 10 motions went to a restart's posture");
    // Sampled at a rate that would make too many samples: refused, naming the rate.
    let err = body.check_motion_rate(1e9).unwrap_err().to_string();
    assert!(err.contains("1e9 Hz"), "{err}");
}

/// The front door takes targets as far as a field pulls (100 m), and refuses farther ones by
/// name, for positions and pose goals alike.
#[test]
fn targets_beyond_a_fields_reach_are_refused_in_metres() {
    use bodyschema::body::PoseGoal;
    use bodyschema::pmp::orientation::Orientation;
    let body = Body::builtin("staubli-tx90l").exact().build().unwrap();
    let err = body.reach([0.6, 0.2, 150.0]).unwrap_err().to_string();
    assert!(err.contains("within ±100 m"), "{err}");
    let pose = Body::builtin("staubli-tx90l")
        .exact()
        .pose_goals(0.1)
        .build()
        .unwrap();
    let goal = PoseGoal {
        position_m: [0.6, -150.0, 0.7],
        orientation: Orientation::parse("z:0,0,-1").unwrap(),
    };
    let err = pose.reach_pose(&[goal]).unwrap_err().to_string();
    assert!(err.contains("within ±100 m"), "{err}");
}

/// The start rule: where the robot file's `[start]` puts each joint (DARWIN's posture for the
/// iCub) when the limits hold it, else the middle of each joint's limits (an iCub kept to
/// ranges that leave the elbow below 70°), never a posture outside the limits; a robot without
/// `[start]` starts at the middle of its limits.
#[test]
fn the_icub_starts_at_darwins_posture_only_where_its_limits_hold_it() {
    use bodyschema::kinematics::{Chain, Limits, builtin};
    use bodyschema::pmp::preset::{self, Knowledge};
    let model = builtin::load("icub").unwrap();
    let chain = Chain::named(model.clone(), "right_arm").unwrap();
    let mut twin = preset::chain_twin(&chain, &Knowledge::Exact).unwrap();
    let q = preset::default_start(&model, &twin.body);
    assert_eq!(q, preset::icub_start(&twin.body));
    let elbow = twin
        .body
        .joints
        .iter()
        .position(|j| j == "r_elbow")
        .unwrap();
    assert!((q[elbow].to_degrees() - 70.0).abs() < 1e-9);
    let mut ranges = twin.body.limits.clone();
    ranges[elbow] = Limits {
        min: 10f64.to_radians(),
        max: 20f64.to_radians(),
    };
    twin.body.restrict_limits(&ranges).unwrap();
    let q = preset::default_start(&model, &twin.body);
    twin.body.check_posture(&q).unwrap();
    assert!(
        (q[elbow].to_degrees() - 15.0).abs() < 1e-9,
        "{}",
        q[elbow].to_degrees()
    );
}

#[test]
fn target_files_are_read_with_the_bad_cell_named() {
    use bodyschema::body::targets::{read_point_targets_mm, read_pose_goals};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.csv");
    let write = |s: &str| std::fs::write(&path, s).unwrap();
    write("a_x,a_y,a_z,b_x,b_y,b_z\n1,2,3,4,5,6\n\n7,8,9,10,11,12\n");
    let pts = ["a".to_string(), "b".to_string()];
    let t = read_point_targets_mm(&path, &pts).unwrap();
    assert_eq!(
        t,
        vec![
            vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
            vec![[7.0, 8.0, 9.0], [10.0, 11.0, 12.0]]
        ]
    );
    assert!(
        read_pose_goals(&path).unwrap().is_none(),
        "no orientation: a point-goal file"
    );
    let e = read_point_targets_mm(&path, &["c".to_string()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("no column 'c_x' or 'x'"), "{e}");
    write("a_x,a_y,a_z\n1,2\n");
    let e = read_point_targets_mm(&path, &pts[..1])
        .unwrap_err()
        .to_string();
    assert!(e.contains("line 2: only 2 cells"), "{e}");
    write("x,y,z,qw,qx,qy,qz\n100,0,50,1,0,0,0\n100,0,50,0,1,0,0\n");
    let g = read_pose_goals(&path).unwrap().unwrap();
    assert_eq!(g.len(), 2);
    assert_eq!(g[0].position_m, [0.1, 0.0, 0.05]);
    write("x,y,z,axis,toward_x,toward_y,toward_z\n100,0,50,z,0,0,-1\n");
    assert_eq!(read_pose_goals(&path).unwrap().unwrap().len(), 1);
    write("x,y,z,axis,toward_x,toward_y,toward_z\n100,0,50,w,0,0,-1\n");
    let e = read_pose_goals(&path).unwrap_err().to_string();
    assert!(e.contains("line 2"), "{e}");
    write("x,y,z,axis,toward_x,toward_y,toward_z,qw,qx,qy,qz\n1,2,3,z,0,0,1,1,0,0,0\n");
    let e = read_pose_goals(&path).unwrap_err().to_string();
    assert!(e.contains("both a quaternion"), "{e}");
    write("x,y,qw,qx,qy,qz\n1,2,1,0,0,0\n");
    let e = read_pose_goals(&path).unwrap_err().to_string();
    assert!(e.contains("needs the columns x, y, z"), "{e}");
    write("x,y,z\n");
    let e = read_point_targets_mm(&path, &pts[..1])
        .unwrap_err()
        .to_string();
    assert!(e.contains("no target rows"), "{e}");
}

/// One spec type for every edge: a spec read from JSON builds the body the builder's methods
/// build (same joints, points, start and restart postures), writes back as it was read, and an
/// unknown field is refused by name.
#[test]
fn a_spec_from_json_builds_the_body_the_builder_builds() {
    use bodyschema::body::{Arms, BodySpec, Knows};
    let json = r#"{
        "robot": { "builtin": "icub" },
        "arms": { "arms": "both", "torso": false },
        "knows": "shipped",
        "restarts": 3,
        "seed": 7
    }"#;
    let spec: BodySpec = serde_json::from_str(json).unwrap();
    assert_eq!(spec.knows, Knows::Shipped);
    let back: BodySpec = serde_json::from_str(&serde_json::to_string(&spec).unwrap()).unwrap();
    assert_eq!(back, spec);
    let from_spec = spec.build().unwrap();
    let built = Body::builtin("icub")
        .arms(Arms::Both, false)
        .shipped()
        .restarts(3)
        .seed(7)
        .build()
        .unwrap();
    assert_eq!(from_spec.joint_names(), built.joint_names());
    assert_eq!(from_spec.point_names(), built.point_names());
    assert_eq!(from_spec.start(), built.start());
    assert_eq!(from_spec.restart_postures(), built.restart_postures());
    assert_eq!(from_spec.restart_postures().len(), 3);
    // The frozen torso: the motor spaces are the torso and both arms, in posture order.
    let segments: Vec<&str> = from_spec.segments().iter().map(|s| s.0).collect();
    assert_eq!(segments, ["torso", "right_arm", "left_arm"]);
    let joints: Vec<&str> = from_spec
        .segments()
        .iter()
        .flat_map(|s| s.1.iter().map(String::as_str))
        .collect();
    assert_eq!(joints, from_spec.joint_names());
    let e = serde_json::from_str::<BodySpec>(r#"{ "robot": { "builtin": "icub" }, "arm": "x" }"#)
        .unwrap_err()
        .to_string();
    assert!(e.contains("arm"), "{e}");
    // Python's default: the shipped schema where one is learnt for the chain, else exact.
    let mut spec = BodySpec::builtin("icub");
    spec.knows = Knows::ShippedOrExact;
    let learnt = spec.clone().build().unwrap();
    assert!(learnt.schema().is_some());
    assert_eq!(learnt.chain().name(), "right_arm_torso");
    spec.chain = Some("left_arm".into());
    assert!(spec.build().unwrap().schema().is_none());
}

/// A reach tuned per call (a service's request) relaxes as told and no more: within the
/// tolerance asked, with at most the restarts asked, cut off past its deadline; recorded, it
/// runs from the start posture to its reach over the duration asked.
#[test]
fn a_tuned_reach_keeps_to_its_tolerance_restarts_duration_and_deadline() {
    use bodyschema::body::{PointGoals, Tuning};
    let body = Body::builtin("staubli-tx90l").build().unwrap();
    let goals = PointGoals::new(&["tcp"], &[vec![[0.6, 0.2, 0.7]], vec![[3.0, 0.0, 0.5]]]).unwrap();
    let t = Tuning {
        tolerance_mm: Some(0.05),
        restarts: Some(2),
        ..Tuning::default()
    };
    let r = body.reach_points_tuned(&goals, body.start(), &t).unwrap();
    assert!(r[0].reached() && r[0].residual_m <= 0.05e-3, "{:?}", r[0]);
    assert!(r[0].true_miss_m(0, [0.6, 0.2, 0.7]) <= 0.05e-3 + 1e-9);
    // 3 m away is out of reach: the start and the 2 restarts asked, no more.
    assert!(!r[1].reached() && r[1].restarts == 2, "{:?}", r[1]);
    let e = body
        .reach_points_tuned(
            &goals,
            body.start(),
            &Tuning {
                restarts: Some(11),
                ..Tuning::default()
            },
        )
        .unwrap_err()
        .to_string();
    assert!(e.contains("11 restarts"), "{e}");
    let late = Tuning {
        deadline: Some(std::time::Instant::now()),
        ..Tuning::default()
    };
    assert!(matches!(
        body.reach_points_tuned(&goals, body.start(), &late),
        Err(bodyschema::Error::DeadlinePassed)
    ));
    // Recorded over 0.5 s in 50 steps, from the start posture, ending at its reach.
    let t = Tuning {
        tau_s: Some(0.5),
        steps: Some(50),
        ..Tuning::default()
    };
    let (r, m) = body
        .record_points_tuned(&goals, 0, body.start(), &t)
        .unwrap();
    assert!(r.reached() && r.restarts == 0, "{r:?}");
    assert_eq!(m.q_at(0), body.start());
    assert_eq!(m.q_at(m.len() - 1), r.q.as_slice());
    assert!(
        (m.t_s[m.len() - 1] - 0.5).abs() < 1e-9,
        "{:?}",
        m.t_s.last()
    );
    assert!(m.len() >= 51);
}

/// A tuned pose reach keeps to the call's pose tolerance, not the body's, by forward kinematics
/// of its joints; recorded, it starts at the start posture and its last sample is the polished
/// posture; a pose tolerance that cannot be checked is refused by name.
#[test]
fn a_tuned_pose_reach_keeps_to_the_calls_pose_tolerance() {
    use bodyschema::body::{Orientation, PoseGoal, PoseTolerance, Tuning};
    let body = Body::builtin("staubli-tx90l")
        .chain("arm")
        .exact()
        .pose_goals(0.1)
        .build()
        .unwrap();
    let goal = PoseGoal {
        position_m: [0.6, 0.1, 0.3],
        orientation: Orientation::pointing("z", [0.0, 0.0, -1.0]).unwrap(),
    };
    let tuned = |position_m, orientation_rad| Tuning {
        pose_tolerance: Some(PoseTolerance {
            position_m,
            orientation_rad,
        }),
        ..Tuning::default()
    };
    // Finer than the body's own 1e-5 m and 1e-5 rad.
    let fine = tuned(1e-8, 1e-8);
    let within = |q: &[f64]| {
        let p = body.fk(q).unwrap()[0];
        let miss = (0..3)
            .map(|k| (p[k] - goal.position_m[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        let turn = body.pose_errors_rad(&goal.orientation, q).unwrap().0;
        miss <= 1e-8 && turn <= 1e-8
    };
    let r = &body.reach_pose_tuned(&[goal], body.start(), &fine).unwrap()[0];
    assert!(r.reach.reached() && within(&r.reach.q), "{r:?}");
    let (r, m) = body.record_pose_tuned(&goal, body.start(), &fine).unwrap();
    assert!(r.reach.reached() && within(&r.reach.q), "{r:?}");
    assert_eq!(m.q_at(0), body.start());
    let last = m.len() - 1;
    assert_eq!(m.q_at(last), r.reach.q.as_slice());
    assert_eq!(m.point_at(last, 0), r.reach.point);
    let bad = tuned(1e-5, 0.0);
    for e in [
        body.reach_pose_tuned(&[goal], body.start(), &bad)
            .unwrap_err(),
        body.record_pose_tuned(&goal, body.start(), &bad)
            .unwrap_err(),
    ] {
        let e = e.to_string();
        assert!(e.contains("orientation_rad = 0e0 rad"), "{e}");
    }
}

/// A pose goal as point goals (the hand and the markers its orientation turns) reaches where
/// `reach_pose` reaches, before its polish, and the orientation errors at its posture are
/// `reach_pose`'s.
#[test]
fn a_pose_goal_as_point_goals_reaches_what_reach_pose_reaches() {
    use bodyschema::body::{Orientation, PoseGoal};
    let body = Body::builtin("staubli-tx90l")
        .exact()
        .pose_goals(0.1)
        .build()
        .unwrap();
    assert_eq!(body.pose_hand(), Some("tcp"));
    let goal = PoseGoal {
        position_m: [0.6, 0.1, 0.3],
        orientation: Orientation::pointing("z", [0.0, 0.0, -1.0]).unwrap(),
    };
    let points = body.pose_point_goals(&goal).unwrap();
    // The hand, and the markers a pointing goal pulls (not the z marker's turn about it).
    assert_eq!(points.points()[0], "tcp");
    assert!(points.points().len() >= 2);
    let as_points = &body.reach_points(&points).unwrap()[0];
    let pose = &body.reach_pose(std::slice::from_ref(&goal)).unwrap()[0];
    assert!(as_points.reached() && pose.reach.reached());
    let dq = as_points
        .q
        .iter()
        .zip(&pose.reach.q)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    // `reach_pose` polishes its relaxation's end to the pose tolerance (1e-5 m, 1e-5 rad); the
    // point goals' relaxation ends on the same branch, a polish away, and less precisely.
    assert!(dq < 1e-3, "{dq} rad apart");
    let (points_model, _) = body
        .pose_errors_rad(&goal.orientation, &as_points.q)
        .unwrap();
    assert!(
        pose.orientation_error_rad <= 1e-5,
        "{}",
        pose.orientation_error_rad
    );
    assert!(pose.orientation_error_rad <= points_model);
    let (model, truth) = body
        .pose_errors_rad(&goal.orientation, &pose.reach.q)
        .unwrap();
    assert_eq!(
        (model, truth),
        (pose.orientation_error_rad, pose.true_orientation_error_rad)
    );
    assert!(truth.to_degrees() < 1.0, "{} deg", truth.to_degrees());
    // A body without markers turns no hand.
    let plain = Body::builtin("staubli-tx90l").build().unwrap();
    assert_eq!(plain.pose_hand(), None);
    assert!(plain.pose_point_goals(&goal).is_err());
}

/// Where the schema was learnt is where its goals are trusted: a target inside the box the
/// paper's MLP was learnt in is, one a metre away is not (its "reached" would be
/// extrapolation); the exact body is trusted everywhere.
#[test]
fn a_goal_is_trusted_inside_the_volume_its_schema_was_learnt_in() {
    use bodyschema::body::PointGoals;
    use bodyschema::schema::shipped;
    let schema = Body::builtin("icub")
        .chain("right_arm_torso")
        .schema(shipped::load(shipped::ICUB_MLP).unwrap())
        .build()
        .unwrap();
    let exact = Body::builtin("icub")
        .chain("right_arm_torso")
        .exact()
        .build()
        .unwrap();
    let near = PointGoals::new(&["r_palm"], &[vec![[-0.30, 0.05, 0.02]]]).unwrap();
    let far = PointGoals::new(&["r_palm"], &[vec![[-1.30, 0.05, 0.02]]]).unwrap();
    let (lo, hi) = schema.trusted_box_m().unwrap();
    assert!((0..3).all(|k| lo[k] <= [-0.30, 0.05, 0.02][k] && [-0.30, 0.05, 0.02][k] <= hi[k]));
    assert!(schema.goal_trusted(&near, 0));
    assert!(!schema.goal_trusted(&far, 0));
    assert!(exact.goal_trusted(&near, 0) && exact.goal_trusted(&far, 0));
}
