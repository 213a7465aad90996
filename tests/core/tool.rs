//! Tools become part of the body: a learnt tool map attached distally, the tip pulled to a goal.

use crate::common;

use bodyschema::kinematics::builtin;
use bodyschema::pmp::preset::{self, Arms, ArmsAdmittance, Knowledge};
use bodyschema::pmp::tool::{RigidTool, grip_map, tool_map};
use bodyschema::pmp::*;
use bodyschema::schema::train::TrainParams;

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn quick_params() -> TrainParams {
    TrainParams {
        lm_epochs: 60,
        max_fail: 20,
        ..Default::default()
    }
}

#[test]
fn one_hand_rod_tip_reaches_its_goal() {
    let model = builtin::load("icub").unwrap();
    let tool = RigidTool::Rod { length_mm: 150.0 };
    let body = preset::two_arms(
        &model,
        Arms::Right,
        &Knowledge::Exact,
        ArmsAdmittance::default(),
        true,
        &["r_palm", "r_wrist"],
    )
    .unwrap();
    let data = tool.babble(&body, 3000, 1, 0.0, 0.0, &icub_arms()).unwrap();
    let schema = tool
        .learn(&data, 16, &quick_params(), &mut |_: &_, _: &_| Ok(true))
        .unwrap();
    let net = PmpNetwork::builder()
        .segment(body.segments[0].clone())
        .segment(body.segments[1].clone())
        .effector(
            "right_arm",
            body.effectors[0].map.clone(),
            &["torso", "right_arm"],
        )
        .tool("rod", tool_map(&schema).unwrap(), &["r_palm", "r_wrist"])
        .build()
        .unwrap();
    let q0 = preset::icub_start(&net);
    let mut ws = net.workspace();
    let (palm, wrist, tip) = (
        net.point_index("r_palm").unwrap(),
        net.point_index("r_wrist").unwrap(),
        net.point_index("rod_tip").unwrap(),
    );
    let true_tip = |ws: &mut bodyschema::pmp::network::NetworkWorkspace, q: &[f64]| {
        body.positions(ws, q).unwrap();
        let mut h = ws.x[3 * palm..3 * palm + 3].to_vec();
        h.extend_from_slice(&ws.x[3 * wrist..3 * wrist + 3]);
        tool.tip(&h)
    };
    let mut bws = body.workspace();
    let mut worst: f64 = 0.0;
    for qd in [
        [10.0, 0.0, 10.0, -50.0, 30.0, 20.0, 60.0, 0.0, -10.0, 0.0],
        [0.0, 5.0, -10.0, -70.0, 50.0, 0.0, 80.0, 20.0, 0.0, 10.0],
    ] {
        let target = true_tip(&mut bws, &common::deg(&qd));
        let fields = Fields {
            attractors: vec![
                Attractor::new(&net, "rod_tip", target, Stiffness::Isotropic(1.0)).unwrap(),
            ],
            joint: JointField::default(),
        };
        let mut relax = Relaxation::new(&net);
        let s = relax
            .relax(&fields, &q0, &RelaxParams::default(), None)
            .unwrap();
        assert_eq!(s.verdict, Verdict::Reached, "{s:?}");
        net.positions(&mut ws, relax.posture()).unwrap();
        assert!(dist(&ws.x[3 * tip..3 * tip + 3], &target) < 1.0);
        // The true tool tip, from the true hand at the final posture.
        worst = worst.max(dist(&true_tip(&mut bws, relax.posture()), &target));
    }
    assert!(worst < 5.0, "true tip {worst} mm from the goal");
}

#[test]
fn two_hand_stick_tip_reaches_its_goal_and_the_grip_holds() {
    let model = builtin::load("icub").unwrap();
    let tool = RigidTool::Stick { beyond_mm: 200.0 };
    let body = preset::two_arms(
        &model,
        Arms::Both,
        &Knowledge::Exact,
        ArmsAdmittance::default(),
        true,
        &[],
    )
    .unwrap();
    let q0 = preset::icub_start(&body);
    let mut bws = body.workspace();
    body.positions(&mut bws, &q0).unwrap();
    let hands0 = bws.x.clone();
    let grip0 = [
        hands0[0] - hands0[3],
        hands0[1] - hands0[4],
        hands0[2] - hands0[5],
    ];
    let grip_len = dist(&hands0[0..3], &hands0[3..6]);
    let data = tool
        .babble(&body, 3000, 2, 0.0, grip_len, &icub_arms())
        .unwrap();
    let schema = tool
        .learn(&data, 16, &quick_params(), &mut |_: &_, _: &_| Ok(true))
        .unwrap();
    let mut b = PmpNetwork::builder();
    for s in &body.segments {
        b = b.segment(s.clone());
    }
    let net = b
        .effector(
            "right_arm",
            body.effectors[0].map.clone(),
            &["torso", "right_arm"],
        )
        .effector(
            "left_arm",
            body.effectors[1].map.clone(),
            &["torso", "left_arm"],
        )
        .tool("stick", tool_map(&schema).unwrap(), &["r_palm", "l_palm"])
        .tool("grip", grip_map("r_palm", "l_palm"), &["r_palm", "l_palm"])
        .build()
        .unwrap();
    // The tip moved by a translation the held stick can make.
    let tip0 = tool.tip(&hands0);
    let target = [tip0[0] - 40.0, tip0[1] + 20.0, tip0[2] - 30.0];
    let fields = Fields {
        attractors: vec![
            Attractor::new(&net, "stick_tip", target, Stiffness::Isotropic(1.0)).unwrap(),
            Attractor::new(&net, "grip", grip0, Stiffness::Isotropic(1.0)).unwrap(),
        ],
        joint: JointField::default(),
    };
    let mut relax = Relaxation::new(&net);
    let s = relax
        .relax(&fields, &q0, &RelaxParams::default(), None)
        .unwrap();
    assert_eq!(s.verdict, Verdict::Reached, "{s:?}");
    body.positions(&mut bws, relax.posture()).unwrap();
    let hands = bws.x.clone();
    let true_tip = tool.tip(&hands);
    assert!(
        dist(&true_tip, &target) < 5.0,
        "true tip {:?} vs {target:?}",
        true_tip
    );
    let grip = [
        hands[0] - hands[3],
        hands[1] - hands[4],
        hands[2] - hands[5],
    ];
    assert!(
        dist(&grip, &grip0) < 1.0,
        "grip moved {}",
        dist(&grip, &grip0)
    );
    // Both arms and the torso took part.
    let q = relax.posture();
    let moved = |r: std::ops::Range<usize>| r.map(|i| (q[i] - q0[i]).abs()).fold(0.0, f64::max);
    assert!(moved(0..3) > 1e-3 && moved(3..10) > 1e-3 && moved(10..17) > 1e-3);
}

/// The iCub's arms, as its robot file declares them.
fn icub_arms() -> bodyschema::kinematics::TwoArms {
    bodyschema::kinematics::builtin::load("icub")
        .unwrap()
        .two_arms()
        .unwrap()
        .clone()
}

#[test]
fn a_tool_is_held_at_the_points_the_robot_file_names() {
    let arms = icub_arms();
    let stick = RigidTool::Stick { beyond_mm: 100.0 };
    let rod = RigidTool::Rod { length_mm: 100.0 };
    assert_eq!(stick.held_at(&arms).unwrap(), ["r_palm", "l_palm"]);
    assert_eq!(rod.held_at(&arms).unwrap(), ["r_palm", "r_wrist"]);
    // An arm with only its hand gives no direction for a rod.
    let mut one_point = arms.clone();
    one_point.right.points.truncate(1);
    let e = rod.held_at(&one_point).unwrap_err().to_string();
    assert!(
        e.contains("rod") && e.contains("right_arm") && e.contains("r_palm"),
        "{e}"
    );
    assert!(stick.held_at(&one_point).is_ok());
}
