//! Ground-truth kinematics against the published test vectors (facts/kinematics.md §1.8, §2.2, §3.2),
//! mirror symmetry, and the analytic Jacobian against finite differences.

use crate::common;

use bodyschema::kinematics::{Chain, builtin};
use common::*;
use nalgebra::DMatrix;

fn assert_mm(got: &[f64], want_mm: [f64; 3], what: &str) {
    for k in 0..3 {
        let err = (got[k] - want_mm[k] * 1e-3).abs();
        // The published vectors are given to 1e-3 mm = 1e-6 m.
        assert!(
            err <= 1e-6,
            "{what} axis {k}: got {} mm, want {} mm",
            got[k] * 1e3,
            want_mm[k]
        );
    }
}

const Q1: [f64; 10] = [10.0, 0.0, 0.0, -30.0, 30.0, 0.0, 45.0, 0.0, 0.0, 0.0];
const Q2: [f64; 10] = [0.0, 0.0, 0.0, -45.0, 30.0, 10.0, 60.0, 0.0, -10.0, 5.0];

#[test]
fn icub_palm_test_vectors() {
    let cases: &[(&str, &str, [f64; 10], [f64; 3])] = &[
        (
            "icub",
            "right_arm_torso",
            [0.0; 10],
            [-10.817, 94.116, -176.780],
        ),
        (
            "icub",
            "left_arm_torso",
            [0.0; 10],
            [-10.817, -94.116, -176.780],
        ),
        (
            "icub-v2",
            "right_arm_torso",
            [0.0; 10],
            [-10.817, 84.136, -180.780],
        ),
        ("icub", "right_arm_torso", Q1, [-298.729, 210.512, -22.989]),
        ("icub", "left_arm_torso", Q1, [-298.729, -210.512, -22.989]),
        (
            "icub-v2",
            "right_arm_torso",
            Q1,
            [-304.209, 202.342, -27.327],
        ),
        ("icub", "right_arm_torso", Q2, [-326.920, 175.119, 139.848]),
        ("icub", "left_arm_torso", Q2, [-326.920, -175.119, 139.848]),
        (
            "icub-v1.7",
            "right_arm_torso",
            Q2,
            [-330.684, 175.416, 141.170],
        ),
        (
            "icub-v2",
            "right_arm_torso",
            Q2,
            [-334.048, 166.302, 138.887],
        ),
        (
            "icub-v2",
            "left_arm_torso",
            Q2,
            [-334.048, -166.302, 138.887],
        ),
    ];
    for (robot, ch, q, want) in cases {
        let c = chain(robot, ch);
        let x = positions(&c, &deg(q));
        assert_mm(&x[..3], *want, &format!("{robot} {ch} {q:?}"));
    }
}

#[test]
fn icub_torso_end_and_palm_orientation() {
    let c = chain("icub", "torso");
    assert_mm(
        &positions(&c, &[0.0; 3]),
        [-7.81, 0.0, 225.3],
        "iCubTorso end",
    );
    // v1 right palm rotation at q = 0: rows [0 1 0; 0 0 -1; -1 0 0].
    let c = chain("icub", "right_arm_torso");
    let mut ws = c.workspace();
    let mut poses = vec![nalgebra::Isometry3::identity(); c.n_points()];
    c.poses(&mut ws, &[0.0; 10], &mut poses).unwrap();
    let r = poses[0].rotation.to_rotation_matrix();
    let want = nalgebra::Matrix3::new(0.0, 1.0, 0.0, 0.0, 0.0, -1.0, -1.0, 0.0, 0.0);
    assert!((r.matrix() - want).abs().max() < 1e-12, "{r}");
}

#[test]
fn staubli_flange_test_vectors() {
    let q = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
    for (robot, zero, at_q) in [
        (
            "staubli-tx90l",
            [50.0, 50.0, 1628.0],
            [484.522, 117.629, 1506.548],
        ),
        (
            "staubli-rx130b",
            [0.0, 0.0, 1910.0],
            [508.106, 71.620, 1772.460],
        ),
    ] {
        let c = chain(robot, "arm").with_points(&["flange", "tcp"]).unwrap();
        let x0 = positions(&c, &[0.0; 6]);
        assert_mm(&x0[..3], zero, robot);
        // At zero the flange is vertical: the TCP is 220 mm above it.
        assert_mm(&x0[3..], [zero[0], zero[1], zero[2] + 220.0], robot);
        assert_mm(&positions(&c, &q)[..3], at_q, robot);
    }
}

#[test]
fn icub_mirror_symmetry() {
    let right = chain("icub", "right_arm_torso");
    let left = chain("icub", "left_arm_torso");
    let mut rng = rng(7);
    let mut worst: f64 = 0.0;
    for _ in 0..1000 {
        let qr = random_posture(&right, &mut rng);
        let mut ql = qr.clone();
        ql[1] = -ql[1]; // torso roll
        ql[2] = -ql[2]; // torso yaw
        let xr = positions(&right, &qr);
        let xl = positions(&left, &ql);
        for p in 0..2 {
            let (r, l) = (&xr[3 * p..3 * p + 3], &xl[3 * p..3 * p + 3]);
            worst = worst
                .max((l[0] - r[0]).abs())
                .max((l[1] + r[1]).abs())
                .max((l[2] - r[2]).abs());
        }
    }
    assert!(worst <= 1e-9, "mirror error {worst} m");
}

#[test]
fn seventeen_dof_tree_matches_the_two_ten_dof_chains() {
    let both = chain("icub", "both_arms_torso");
    let right = chain("icub", "right_arm_torso");
    let left = chain("icub", "left_arm_torso");
    assert_eq!(both.dof(), 17);
    let mut rng = rng(3);
    for _ in 0..100 {
        let q = random_posture(&both, &mut rng);
        let x = positions(&both, &q);
        let qr: Vec<f64> = q[..10].to_vec();
        let ql: Vec<f64> = q[..3].iter().chain(&q[10..]).copied().collect();
        let xr = positions(&right, &qr);
        let xl = positions(&left, &ql);
        for k in 0..3 {
            assert!((x[k] - xr[k]).abs() < 1e-12);
            assert!((x[3 + k] - xl[k]).abs() < 1e-12);
        }
    }
}

/// Relative Frobenius error between the analytic Jacobian and central differences.
pub fn jacobian_error(c: &Chain, q: &[f64]) -> f64 {
    let mut ws = c.workspace();
    let mut x = vec![0.0; c.n_outputs()];
    let mut j = DMatrix::zeros(c.n_outputs(), c.dof());
    c.jacobian(&mut ws, q, &mut x, &mut j).unwrap();
    let fd = finite_difference_jacobian(
        |q, x| c.positions(&mut ws, q, x).unwrap(),
        q,
        c.n_outputs(),
        1e-6,
    );
    (&j - &fd).norm() / j.norm().max(1e-12)
}

#[test]
fn analytic_jacobian_equals_finite_differences_for_every_builtin_chain() {
    let mut rng = rng(11);
    for name in builtin::names() {
        let model = builtin::load(&name).unwrap();
        for spec in &model.chains {
            let c = Chain::named(model.clone(), &spec.name).unwrap();
            for _ in 0..20 {
                let q = random_posture(&c, &mut rng);
                let e = jacobian_error(&c, &q);
                assert!(e <= 1e-6, "{name}/{}: relative error {e}", spec.name);
            }
        }
    }
}

#[test]
fn jacobian_columns_of_joints_that_do_not_move_a_point_are_zero() {
    // In the 17-DoF chain the left-arm joints do not move the right palm.
    let c = chain("icub", "both_arms_torso");
    let mut ws = c.workspace();
    let mut x = vec![0.0; c.n_outputs()];
    let mut j = DMatrix::zeros(c.n_outputs(), 17);
    let q = random_posture(&c, &mut rng(5));
    c.jacobian(&mut ws, &q, &mut x, &mut j).unwrap();
    for col in 10..17 {
        assert_eq!(j.fixed_view::<3, 1>(0, col).norm(), 0.0);
    }
    for col in 3..10 {
        assert_eq!(j.fixed_view::<3, 1>(3, col).norm(), 0.0);
    }
}

#[test]
fn wrong_joint_count_and_limits_are_errors_naming_the_joint() {
    let c = chain("icub", "right_arm_torso");
    let mut ws = c.workspace();
    let mut x = vec![0.0; c.n_outputs()];
    let e = c
        .positions(&mut ws, &[0.0; 9], &mut x)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("takes 10 joint values") && e.contains("got 9"),
        "{e}"
    );
    let mut q = deg(&Q1);
    q[6] = 2.5; // elbow, max 106 deg = 1.85 rad
    let e = c.check_limits(&q).unwrap_err().to_string();
    assert!(
        e.contains("r_elbow") && e.contains("outside its limits"),
        "{e}"
    );
    q[6] = f64::NAN;
    let e = c.positions(&mut ws, &q, &mut x).unwrap_err().to_string();
    assert!(e.contains("r_elbow") && e.contains("not a finite"), "{e}");
    assert!(c.check_limits(&deg(&Q1)).is_ok());
}

#[test]
fn unknown_robot_chain_and_point_are_errors() {
    let e = builtin::load("icub-v9").unwrap_err().to_string();
    assert!(e.contains("icub-v9") && e.contains("icub-v2"), "{e}");
    let m = builtin::load("icub").unwrap();
    let e = Chain::named(m.clone(), "tail").unwrap_err().to_string();
    assert!(e.contains("'tail'") && e.contains("right_arm_torso"), "{e}");
    let e = chain("icub", "right_arm")
        .with_points(&["nose"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("'nose'"), "{e}");
}

/// Every value of a robot file is traced to a tag of its `[sources]`, a fixed row carries no
/// joint settings, and `default_variant` cannot claim a variant: each refused naming the row.
#[test]
fn robot_files_trace_every_value_and_refuse_settings_without_a_joint() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/robots/staubli-tx90l.toml"
    ))
    .unwrap();
    use bodyschema::kinematics::robot_file::RobotFile;
    RobotFile::parse(&text, "tx.toml")
        .unwrap()
        .build(None, "tx.toml")
        .unwrap();
    let refused = |from: &str, to: &str| {
        assert!(text.contains(from), "{from}");
        let t = text.replacen(from, to, 1);
        RobotFile::parse(&t, "tx.toml")
            .and_then(|f| f.build(None, "tx.toml"))
            .unwrap_err()
            .to_string()
    };
    let m = refused("source = \"FACTS row 2;", "source = \"NOPE row 2;");
    assert!(
        m.contains("tx.toml") && m.contains("j2") && m.contains("NOPE") && m.contains("FACTS"),
        "{m}"
    );
    let m = refused("source = \"MG training-data", "source = \"  training-data");
    assert!(m.contains("point 'tcp'") && m.contains("tags:"), "{m}");
    let m = refused(
        "source = \"FACTS row 1; limits TXURDF joint_1; shoulder = joint 2 axis\"",
        "source = \" \"",
    );
    assert!(m.contains("j1") && m.contains("empty"), "{m}");
    let m = refused(
        "[[point]]",
        "[[segment]]\nname = \"stub\"\nparent = \"flange\"\nrows = [{ a = 0.0, d = 0.1, \
         alpha_deg = 0, offset_deg = 0, home_deg = 3, source = \"FACTS\" }]\n\n[[point]]",
    );
    assert!(m.contains("stub") && m.contains("home_deg"), "{m}");
    // The iCub file names v1 as what its plain name loads; naming a variant is a contradiction.
    let icub =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/robots/icub.toml")).unwrap();
    let t = icub.replacen("default_variant = \"v1\"", "default_variant = \"v2\"", 1);
    let m = RobotFile::parse(&t, "icub.toml")
        .unwrap()
        .build(None, "icub.toml")
        .unwrap_err()
        .to_string();
    assert!(m.contains("default_variant 'v2'"), "{m}");
}

/// A robot file's `[start]` sets where each joint's reaches start: the iCub's is DARWIN's posture
/// for every variant, an unknown joint, an angle outside its limits or an untraced source are
/// refused naming them, and robots without one have no start.
#[test]
fn the_start_posture_comes_from_the_robot_file_and_is_checked() {
    for name in ["icub", "icub-v2"] {
        let m = builtin::load(name).unwrap();
        let deg = |j: &str| {
            m.joints[m.joint_index(j).unwrap()]
                .start
                .unwrap()
                .to_degrees()
        };
        for (j, d) in [
            ("torso_pitch", 0.0),
            ("r_shoulder_pitch", -80.0),
            ("l_shoulder_roll", 45.0),
            ("r_shoulder_yaw", 20.0),
            ("l_elbow", 70.0),
            ("r_wrist_yaw", 0.0),
        ] {
            assert!((deg(j) - d).abs() < 1e-9, "{name} {j}: {}", deg(j));
        }
        assert!(m.joints.iter().all(|j| j.start.is_some()), "{name}");
    }
    let tx = builtin::load("staubli-tx90l").unwrap();
    assert!(tx.joints.iter().all(|j| j.start.is_none()));
    let m = icub_file_refused("r_elbow = 70", "r_elbow = 200");
    assert!(
        m.contains("icub.toml") && m.contains("deg.r_elbow = 200") && m.contains("limits"),
        "{m}"
    );
    let m = icub_file_refused("r_elbow = 70", "r_elbo = 70");
    assert!(m.contains("no joint 'r_elbo'"), "{m}");
    let m = icub_file_refused("source = \"DARWIN initial", "source = \"NOPE initial");
    assert!(m.contains("[start]") && m.contains("NOPE"), "{m}");
    let m = icub_file_refused("r_elbow = 70", "r_elbow = inf");
    assert!(m.contains("r_elbow") && m.contains("not finite"), "{m}");
}

#[test]
fn the_arms_and_their_mirror_rule_come_from_the_robot_file_and_are_checked() {
    use bodyschema::kinematics::Side;
    let m = builtin::load("icub").unwrap();
    let a = m.two_arms().unwrap();
    assert_eq!(a.torso, ["torso_pitch", "torso_roll", "torso_yaw"]);
    assert_eq!(a.right.hand(), "r_palm");
    assert_eq!(a.left.points, ["l_palm", "l_wrist"]);
    assert_eq!(a.right.joints.len(), 7);
    assert_eq!(a.mirrored_name("r_elbow"), "l_elbow");
    assert_eq!(a.mirrored_name("l_wrist"), "r_wrist");
    assert_eq!(a.mirrored_name("torso_roll"), "torso_roll");
    assert_eq!(
        a.mirror_negates.as_deref(),
        Some(&["torso_roll".to_string(), "torso_yaw".to_string()][..])
    );
    // A frame an arm's joint moves is on that arm; the torso's are on neither.
    assert_eq!(m.side_of_frame("r_wrist"), Some(Side::Right));
    assert_eq!(m.side_of_frame("l_torso_yaw_link"), None);
    assert_eq!(m.side_of_frame("neck_base"), None);
    // The mirror rule as declared is the iCub's symmetry: the left palm at q is the right palm
    // at q with torso roll and yaw negated, y mirrored (facts/kinematics.md §1.7).
    let right = Chain::named(m.clone(), "right_arm_torso")
        .unwrap()
        .with_points(&["r_palm"])
        .unwrap();
    let left = Chain::named(m.clone(), "left_arm_torso")
        .unwrap()
        .with_points(&["l_palm"])
        .unwrap();
    let q = [0.2, 0.3, -0.25, -0.9, 0.8, 0.4, 1.1, 0.2, -0.3, 0.1];
    let flipped: Vec<f64> = left
        .joint_names()
        .zip(q)
        .map(|(j, v)| {
            if a.mirror_negates.as_ref().unwrap().iter().any(|n| n == j) {
                -v
            } else {
                v
            }
        })
        .collect();
    let (mut wr, mut wl) = (right.workspace(), left.workspace());
    let (mut xr, mut xl) = ([0.0; 3], [0.0; 3]);
    right.positions(&mut wr, &flipped, &mut xr).unwrap();
    left.positions(&mut wl, &q, &mut xl).unwrap();
    assert!(
        (xl[0] - xr[0]).abs() < 1e-12
            && (xl[1] + xr[1]).abs() < 1e-12
            && (xl[2] - xr[2]).abs() < 1e-12,
        "{xl:?} {xr:?}"
    );
    // A robot without the table has no arms, and says so.
    let tx = builtin::load("staubli-tx90l").unwrap();
    let e = tx.two_arms().unwrap_err().to_string();
    assert!(e.contains("staubli-tx90l") && e.contains("[arms]"), "{e}");
    let e = icub_file_refused("left = \"left_arm\"", "left = \"left_leg\"");
    assert!(
        e.contains("icub.toml") && e.contains("left = 'left_leg'"),
        "{e}"
    );
    let e = icub_file_refused("left = \"left_arm\"", "left = \"left_arm_torso\"");
    assert!(e.contains("[arms]") && e.contains("arms differ"), "{e}");
    let e = icub_file_refused("torso = \"torso\"\nright", "torso = \"right_arm\"\nright");
    assert!(e.contains("more than one"), "{e}");
    let e = icub_file_refused(
        "mirror_negates = [\"torso_roll\"",
        "mirror_negates = [\"neck_roll\"",
    );
    assert!(
        e.contains("mirror_negates") && e.contains("neck_roll"),
        "{e}"
    );
}

/// The error loading `robots/icub.toml` with its first `from` replaced by `to`.
fn icub_file_refused(from: &str, to: &str) -> String {
    use bodyschema::kinematics::robot_file::RobotFile;
    let icub =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/robots/icub.toml")).unwrap();
    assert!(icub.contains(from), "{from}");
    RobotFile::parse(&icub.replacen(from, to, 1), "icub.toml")
        .and_then(|f| f.build(None, "icub.toml"))
        .unwrap_err()
        .to_string()
}
