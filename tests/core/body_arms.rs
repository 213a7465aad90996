//! The front door for what `reach` does: the iCub's arms, the start rule and checked start
//! postures, multi-point goals, the approach, trusted volumes and recorded reaches.

use bodyschema::body::{Approach, Body, PointGoals, start};
use bodyschema::io::trajectory::{RobotSource, TrajectoryFile};
use bodyschema::pmp::preset::{self, Arms};

#[test]
fn a_both_arm_icub_reaches_two_targets_with_a_shared_torso() {
    for shipped in [false, true] {
        let b = Body::builtin("icub").arms(Arms::Both, true);
        let body = if shipped { b.shipped() } else { b.exact() }
            .build()
            .unwrap();
        assert_eq!(body.goal_points(), ["r_palm", "l_palm"]);
        assert_eq!(body.dof(), 17);
        let goals = PointGoals::new(
            &["r_palm", "l_palm"],
            &[vec![[-0.30, 0.08, 0.04], [-0.30, -0.08, 0.04]]],
        )
        .unwrap();
        let r = body.reach_points(&goals).unwrap().pop().unwrap();
        assert!(r.reached(), "shipped {shipped}: {:?}", r.verdict);
        for (k, t) in [[-0.30, 0.08, 0.04], [-0.30, -0.08, 0.04]]
            .iter()
            .enumerate()
        {
            assert!(
                r.true_miss_m(k, *t) < 1e-3,
                "{k}: {} m",
                r.true_miss_m(k, *t)
            );
        }
        // The shipped right-arm schema is trusted in its box, the left arm in its mirror.
        let boxes = body.trusted_boxes_mm();
        assert_eq!(boxes.len(), 2);
        if shipped {
            let (r, l) = bodyschema::tasks::known::arm_boxes(
                body.knowledge(),
                body.chain().model().two_arms().unwrap(),
            );
            assert_eq!((boxes[0].1, boxes[1].1), (r, l));
        } else {
            assert!(boxes.iter().all(|(_, b)| b.is_none()));
        }
    }
    // A frozen torso stays where it started.
    let body = Body::builtin("icub")
        .arms(Arms::Right, false)
        .build()
        .unwrap();
    let goals = PointGoals::new(&["r_palm"], &[vec![[-0.28, 0.12, 0.05]]]).unwrap();
    let r = body.reach_points(&goals).unwrap().pop().unwrap();
    assert_eq!(&r.q[..3], &body.start()[..3]);
}

#[test]
fn one_start_rule_the_icub_at_darwin_s_posture_the_others_at_mid_limits() {
    let icub = Body::builtin("icub")
        .arms(Arms::Both, true)
        .build()
        .unwrap();
    assert_eq!(icub.start(), preset::icub_start(&icub.twin().body));
    let chain = Body::builtin("icub").chain("left_arm").build().unwrap();
    assert_eq!(chain.start(), preset::icub_start(&chain.twin().body));
    for body in [
        Body::builtin("staubli-tx90l").build().unwrap(),
        Body::urdf(
            "tests/fixtures/urdf/panda.urdf",
            "panda_link0",
            "panda_hand",
        )
        .build()
        .unwrap(),
    ] {
        let mid: Vec<f64> = body.limits().iter().map(|(a, b)| 0.5 * (a + b)).collect();
        assert_eq!(body.start(), mid);
        // The iCub's start posture is the iCub's: a body that is not the iCub gets none of
        // its angles from `icub_start`, only the start rule of a robot without `[start]`.
        assert_eq!(preset::icub_start(&body.twin().body), mid);
        assert_eq!(
            body.start(),
            start::default_start(body.chain().model(), &body.twin().body)
        );
    }
}

#[test]
fn a_start_posture_outside_the_limits_is_refused_naming_the_joint() {
    let mut q = preset::icub_start(
        &Body::builtin("icub")
            .arms(Arms::Right, true)
            .build()
            .unwrap()
            .twin()
            .body,
    );
    q[6] = 300f64.to_radians(); // r_elbow
    let e = Body::builtin("icub")
        .arms(Arms::Right, true)
        .start(&q)
        .build()
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("r_elbow") && e.contains("outside its limits"),
        "{e}"
    );
    let e = Body::builtin("staubli-tx90l")
        .start(&[0.0; 3])
        .build()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("3 values") && e.contains("j6"), "{e}");
    // Within the limits it is where reaches start.
    let mut body = Body::builtin("staubli-tx90l")
        .start(&[0.0; 6])
        .build()
        .unwrap();
    assert_eq!(body.start(), [0.0; 6]);
    let e = body
        .set_start(&[0.0, 3.0, 0.0, 0.0, 0.0, 0.0])
        .unwrap_err()
        .to_string();
    assert!(e.contains("'j2'"), "{e}");
}

#[test]
fn arms_need_the_icub_and_wrists_need_a_body_that_gives_them() {
    let e = Body::builtin("staubli-tx90l")
        .arms(Arms::Right, true)
        .build()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("staubli-tx90l") && e.contains("chains"), "{e}");
    let e = Body::builtin("icub")
        .arms(Arms::Right, true)
        .points(&["r_palm", "r_wrist"])
        .shipped()
        .build()
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("'r_wrist'") && e.contains("its points: r_palm"),
        "{e}"
    );
}

#[test]
fn the_approach_pulls_the_wrist_above_the_palm() {
    let body = Body::builtin("icub")
        .arms(Arms::Right, true)
        .points(&["r_palm", "r_wrist"])
        .build()
        .unwrap();
    let goals = body.goals_mm(vec![vec![[-300.0, 50.0, 20.0]]]).unwrap();
    let above = body.with_approach(&goals, Approach::Above).unwrap();
    assert_eq!(above.points(), ["r_palm", "r_wrist"]);
    let [p, w] = [above.targets_mm(0)[0], above.targets_mm(0)[1]];
    assert_eq!((p[0], p[1]), (w[0], w[1]));
    assert!(w[2] > p[2] + 10.0, "{p:?} {w:?}");
    let r = body.reach_points(&above).unwrap().pop().unwrap();
    assert!(r.reached(), "{:?}", r.verdict);
    // Without the wrist the approach is refused, naming it.
    let palm = Body::builtin("icub")
        .arms(Arms::Right, true)
        .build()
        .unwrap();
    let goals = palm.goals_mm(vec![vec![[-300.0, 50.0, 20.0]]]).unwrap();
    let e = palm.with_approach(&goals, Approach::Side).unwrap_err();
    assert!(e.to_string().contains("'r_wrist'"), "{e}");
    // From the side is outward: the left hand's wrist lies further left (−y), the right's right.
    let left = Body::builtin("icub")
        .arms(Arms::Left, true)
        .points(&["l_palm", "l_wrist"])
        .build()
        .unwrap();
    let goals = left.goals_mm(vec![vec![[-300.0, -50.0, 20.0]]]).unwrap();
    let side = left.with_approach(&goals, Approach::Side).unwrap();
    assert_eq!(side.points(), ["l_palm", "l_wrist"]);
    let [p, w] = [side.targets_mm(0)[0], side.targets_mm(0)[1]];
    assert!(
        w[1] < p[1] - 10.0 && w[0] == p[0] && w[2] == p[2],
        "{p:?} {w:?}"
    );
    // A robot without arms has no wrist to approach with, and says so.
    let tx = Body::builtin("staubli-tx90l").exact().build().unwrap();
    let goals = tx.goals_mm(vec![vec![[600.0, 0.0, 500.0]]]).unwrap();
    let e = tx
        .with_approach(&goals, Approach::Above)
        .unwrap_err()
        .to_string();
    assert!(e.contains("approach") && e.contains("[arms]"), "{e}");
}

#[test]
fn a_recorded_reach_is_written_as_the_trajectory_file_or_a_table() {
    let body = Body::builtin("icub")
        .arms(Arms::Right, true)
        .schema_file("schemas/icub-right_arm_torso.safetensors")
        .build()
        .unwrap();
    let goals = body.goals_mm(vec![vec![[-300.0, 50.0, 20.0]]]).unwrap();
    let r = body.reach_points(&goals).unwrap().pop().unwrap();
    let rec = body.record_points(&goals, 0, &r, 20).unwrap();
    let f = &rec.file;
    assert_eq!(
        f.robot,
        Some(RobotSource::Builtin {
            builtin: "icub".into()
        })
    );
    assert_eq!(f.knowledge.as_deref(), Some("its schema"));
    assert_eq!(f.targets_mm["r_palm"], [-300.0, 50.0, 20.0]);
    assert!(f.trusted_box_mm.contains_key("r_palm"));
    assert_eq!(f.samples.len(), rec.trajectory.len());
    assert_eq!(f.samples[0].q_rad, body.start());
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("t.json");
    f.write_as(&json).unwrap();
    let back = TrajectoryFile::read(&json).unwrap();
    assert_eq!((&back.points, &back.targets_mm), (&f.points, &f.targets_mm));
    assert_eq!(back.samples.len(), f.samples.len());
    let csv = dir.path().join("t.csv");
    f.write_as(&csv).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.starts_with("t_s,torso_pitch_rad,"), "{text}");
    assert_eq!(text.lines().count(), f.samples.len() + 1);
    let e = f.write_as(&dir.path().join("t.txt")).unwrap_err();
    assert!(
        e.to_string().contains("extension 'txt' is not csv or json"),
        "{e}"
    );
    // The far target of the paper's schema ends outside its learnt volume: named.
    let far = body.goals_mm(vec![vec![[-250.0, 0.0, 250.0]]]).unwrap();
    let r = body.reach_points(&far).unwrap().pop().unwrap();
    let x = body.extrapolations(&r.q).unwrap();
    assert_eq!(x.len(), 1);
    assert_eq!(x[0].point, "r_palm");
}
