//! Pose goals: the hand's position and orientation as PMP fields on markers (`pmp::orientation`),
//! through the front door. Targets are the description's own hand poses at random postures, so
//! every one is reachable.

use crate::common;

use bodyschema::body::{Body, PoseGoal};
use bodyschema::pmp::orientation::Orientation;
use nalgebra::{Isometry3, UnitQuaternion, Vector3};

/// The hand's pose (m) by the description at `q`.
pub(crate) fn hand_pose(body: &Body, q: &[f64]) -> Isometry3<f64> {
    let chain = body.chain();
    let mut ws = chain.workspace();
    let mut poses = vec![Isometry3::identity(); chain.n_points()];
    chain.poses(&mut ws, q, &mut poses).unwrap();
    poses[0]
}

/// `n` reachable full-pose goals: the hand's poses at random in-limit postures.
fn pose_goals(body: &Body, n: usize, seed: u64) -> Vec<PoseGoal> {
    let mut r = common::rng(seed);
    (0..n)
        .map(|_| {
            let q = common::random_posture(body.chain(), &mut r);
            let p = hand_pose(body, &q);
            PoseGoal {
                position_m: p.translation.vector.into(),
                orientation: Orientation::Full(p.rotation),
            }
        })
        .collect()
}

fn success(body: &Body, goals: &[PoseGoal]) -> f64 {
    let r = body.reach_pose(goals).unwrap();
    let ok = r
        .iter()
        .zip(goals)
        .filter(|(r, g)| r.within(g, 1.0, 1.0))
        .count();
    ok as f64 / goals.len() as f64
}

#[test]
fn orientation_errors_are_angles() {
    let q = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
    let lever = 100.0;
    let p = [10.0, 20.0, 30.0];
    let markers = |rot: UnitQuaternion<f64>| {
        [0, 1, 2].map(|a| {
            let m: Vector3<f64> = Vector3::from(p) + rot * (lever * Vector3::<f64>::ith(a, 1.0));
            [m.x, m.y, m.z]
        })
    };
    let full = Orientation::Full(q);
    assert!(full.error(p, markers(q)) < 1e-12);
    let turned = q * UnitQuaternion::from_euler_angles(0.0, 0.0, 0.05);
    assert!((full.error(p, markers(turned)) - 0.05).abs() < 1e-9);
    // z down: the hand's z axis along -Z of the root; turning about it changes nothing.
    let down = Orientation::pointing("z", [0.0, 0.0, -1.0]).unwrap();
    let flipped = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
    assert!(down.error(p, markers(flipped)) < 1e-9);
    let spun = UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0) * flipped;
    assert!(down.error(p, markers(spun)) < 1e-9);
    let up = Orientation::pointing("-z", [0.0, 0.0, -1.0]).unwrap();
    assert!((up.error(p, markers(flipped)) - std::f64::consts::PI).abs() < 1e-9);
    // Bad orientations name what is wrong.
    for (e, needle) in [
        (
            Orientation::quaternion([1.0, 1.0, 0.0, 0.0]).unwrap_err(),
            "unit quaternion",
        ),
        (
            Orientation::quaternion([f64::NAN, 0.0, 0.0, 1.0]).unwrap_err(),
            "unit quaternion",
        ),
        (
            Orientation::pointing("w", [0.0, 0.0, 1.0]).unwrap_err(),
            "hand axis 'w'",
        ),
        (
            Orientation::pointing("z", [0.0, 0.0, 0.0]).unwrap_err(),
            "non-zero direction",
        ),
        (
            Orientation::axis_angle([0.0, 0.0, 1.0], f64::INFINITY).unwrap_err(),
            "angle",
        ),
    ] {
        assert!(e.to_string().contains(needle), "{e}");
    }
}

#[test]
fn the_exact_icub_and_a_six_axis_arm_reach_full_poses() {
    for (robot, chain, seed, least) in [
        ("icub", "right_arm_torso", 1, 0.9),
        ("staubli-tx90l", "arm", 2, 0.9),
    ] {
        let body = Body::builtin(robot)
            .chain(chain)
            .exact()
            .pose_goals(0.1)
            .restarts(20)
            .build()
            .unwrap();
        let goals = pose_goals(&body, 100, seed);
        let s = success(&body, &goals);
        eprintln!(
            "{robot}: {:.0} % of 100 full poses within 1 mm and 1°",
            100.0 * s
        );
        assert!(s >= least, "{robot}: {s}");
    }
}

#[test]
fn one_hand_axis_is_reached_with_the_hand_free_about_it() {
    let body = Body::builtin("staubli-tx90l")
        .chain("arm")
        .exact()
        .pose_goals(0.1)
        .build()
        .unwrap();
    // Each goal keeps a posture's position and the direction of its hand's z axis only.
    let goals: Vec<PoseGoal> = pose_goals(&body, 100, 3)
        .into_iter()
        .map(|g| {
            let Orientation::Full(q) = g.orientation else {
                unreachable!()
            };
            let z = q * Vector3::z();
            PoseGoal {
                position_m: g.position_m,
                orientation: Orientation::pointing("z", [z.x, z.y, z.z]).unwrap(),
            }
        })
        .collect();
    let r = body.reach_pose(&goals).unwrap();
    let ok = r
        .iter()
        .zip(&goals)
        .filter(|(r, g)| r.within(g, 1.0, 1.0))
        .count();
    assert!(ok >= 90, "{ok} of 100");
}

#[test]
fn pose_goals_need_the_markers() {
    let plain = Body::builtin("staubli-tx90l")
        .chain("arm")
        .exact()
        .build()
        .unwrap();
    let goal = PoseGoal {
        position_m: [0.5, 0.0, 0.5],
        orientation: Orientation::pointing("z", [0.0, 0.0, -1.0]).unwrap(),
    };
    let e = plain.reach_pose(&[goal]).unwrap_err().to_string();
    assert!(e.contains(".pose_goals("), "{e}");
    let e = Body::builtin("icub")
        .chain("right_arm_torso")
        .shipped()
        .pose_goals(0.1)
        .build()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("has no point 'r_palm+x'"), "{e}");
    let e = Body::builtin("icub")
        .exact()
        .pose_goals(f64::NAN)
        .build()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("marker lever NaN m"), "{e}");
}

/// A kinematic-chain schema learnt from babbling with the hand's markers among its points knows
/// the hand's frame, and takes pose goals as the description does.
#[test]
fn a_chain_schema_learnt_with_the_markers_reaches_full_poses() {
    use bodyschema::babble::{BabbleParams, babble};
    use bodyschema::schema::chain_fit::ChainFitParams;
    use bodyschema::schema::fit::fit_chain_schema;
    let exact = Body::builtin("staubli-tx90l")
        .chain("arm")
        .exact()
        .pose_goals(0.1)
        .build()
        .unwrap();
    let data = babble(
        exact.chain(),
        &BabbleParams {
            samples: 500,
            seed: 4,
            noise_mm: 0.2,
            ..BabbleParams::default()
        },
    )
    .unwrap();
    let (schema, _) = fit_chain_schema(
        &data,
        Some(exact.chain()),
        false,
        &ChainFitParams::default(),
        &mut |_, _| true,
    )
    .unwrap();
    assert_eq!(schema.points()[1], "tcp+x");
    let body = Body::builtin("staubli-tx90l")
        .chain("arm")
        .schema(schema)
        .pose_goals(0.1)
        .restarts(20)
        .build()
        .unwrap();
    let goals = pose_goals(&body, 100, 5);
    let s = success(&body, &goals);
    // The schema's markers sit a little off the ideal frame (learnt from noisy samples); a
    // pose goal asks only for the geometry the schema holds, so its own model reaches the
    // tolerance, mostly from the start posture.
    let r = body.reach_pose(&goals).unwrap();
    let in_model = r.iter().filter(|r| r.reach.reached()).count();
    let restarts = r.iter().map(|r| r.reach.restarts).sum::<usize>() as f64 / 100.0;
    eprintln!(
        "chain schema: {:.0} % of 100 full poses within 1 mm and 1°; {in_model} reached to \
         1e-5 m and 1e-5 rad in the model, {restarts:.2} restarts a goal",
        100.0 * s
    );
    assert!(s >= 0.9, "{s}");
    assert!(in_model >= 90, "{in_model}");
    assert!(restarts < 5.0, "{restarts}");
}

/// The hand's distance (m) and angle (rad) from `goal` at `q`, by the description's own poses:
/// forward kinematics apart from the reach's bookkeeping. The angle from the relative
/// quaternion's sine and cosine, exact to rounding near 0.
pub(crate) fn fk_errors(body: &Body, goal: &PoseGoal, q: &[f64]) -> (f64, f64) {
    let p = hand_pose(body, q);
    let Orientation::Full(want) = goal.orientation else {
        unreachable!()
    };
    let d = (p.translation.vector - Vector3::from(goal.position_m)).norm();
    let r = want.inverse() * p.rotation;
    (d, 2.0 * r.imag().norm().atan2(r.scalar().abs()))
}

fn within_limits(body: &Body, q: &[f64]) -> bool {
    body.limits()
        .iter()
        .zip(q)
        .all(|((lo, hi), v)| v >= lo && v <= hi)
}

/// By default a full pose goal is reached to TRAC-IK's precision, 1e-5 m and 1e-5 rad, by
/// forward kinematics of the joints returned; the joints stay within their limits; a goal said
/// to be reached is within the tolerance, and the errors reported are those the joints give.
#[test]
fn full_poses_are_reached_to_the_default_tolerance_by_fk_within_limits() {
    let fixtures = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/urdf");
    let bodies = [
        Body::urdf(format!("{fixtures}/ur5.urdf"), "base_link", "tool0"),
        Body::urdf(
            format!("{fixtures}/panda.urdf"),
            "panda_link0",
            "panda_link8",
        ),
        Body::builtin("icub").chain("right_arm_torso"),
    ];
    for (k, b) in bodies.into_iter().enumerate() {
        let body = b.exact().pose_goals(0.1).build().unwrap();
        let t = body.pose_tolerance();
        assert_eq!((t.position_m, t.orientation_rad), (1e-5, 1e-5));
        let goals = pose_goals(&body, 30, 40 + k as u64);
        let results = body.reach_pose(&goals).unwrap();
        let mut ok = 0;
        for (g, r) in goals.iter().zip(&results) {
            assert!(within_limits(&body, &r.reach.q), "{:?}", r.reach.q);
            let (d, a) = fk_errors(&body, g, &r.reach.q);
            assert!((d - r.reach.true_miss_m(g.position_m)).abs() < 1e-12, "{d}");
            assert!((a - r.true_orientation_error_rad).abs() < 1e-9, "{a}");
            assert!(r.time_s > 0.0 && r.time_s.is_finite());
            if r.reach.reached() {
                assert!(d <= 1e-5 && a <= 1e-5, "reached, yet {d} m, {a} rad");
            }
            ok += usize::from(d <= 1e-5 && a <= 1e-5);
        }
        let name = body.chain().name().to_string();
        eprintln!("{name}: {ok} of 30 full poses within 1e-5 m and 1e-5 rad");
        // Measured 30 of 30 on each (reports/pose-precision/); margin for other seeds.
        assert!(ok >= 26, "{name}: {ok} of 30");
    }
}

/// A tighter tolerance is reached too, down to where f64 can still check it; a tolerance that
/// is no number, ≤ 0 or finer than that is refused by name.
#[test]
fn pose_tolerances_are_reached_as_asked_and_bad_ones_are_named() {
    use bodyschema::body::{MIN_POSE_TOLERANCE, PoseTolerance};
    let mut body = Body::builtin("staubli-tx90l")
        .chain("arm")
        .exact()
        .pose_goals(0.1)
        .build()
        .unwrap();
    body.set_pose_tolerance(PoseTolerance {
        position_m: 1e-9,
        orientation_rad: 1e-9,
    })
    .unwrap();
    let goals = pose_goals(&body, 10, 41);
    let results = body.reach_pose(&goals).unwrap();
    let mut ok = 0;
    for (g, r) in goals.iter().zip(&results) {
        let (d, a) = fk_errors(&body, g, &r.reach.q);
        if r.reach.reached() {
            assert!(d <= 1e-9 && a <= 1e-9, "reached, yet {d} m, {a} rad");
            ok += 1;
        }
    }
    assert!(ok >= 8, "{ok} of 10 within 1e-9");
    for (position_m, orientation_rad, needle) in [
        (0.0, 1e-5, "position_m = 0e0 m must be a finite number > 0"),
        (
            -1e-5,
            1e-5,
            "position_m = -1e-5 m must be a finite number > 0",
        ),
        (
            1e-5,
            f64::NAN,
            "orientation_rad = NaN rad must be a finite number > 0",
        ),
        (1e-13, 1e-5, "finer than f64 arithmetic can check"),
        (
            1e-5,
            MIN_POSE_TOLERANCE / 2.0,
            "finer than f64 arithmetic can check",
        ),
        (2.0, 1e-5, "is over 1 m"),
    ] {
        let e = body
            .set_pose_tolerance(PoseTolerance {
                position_m,
                orientation_rad,
            })
            .unwrap_err()
            .to_string();
        assert!(e.contains(needle), "{e}");
    }
    // A refused tolerance leaves the body's as it was.
    assert_eq!(body.pose_tolerance().position_m, 1e-9);
    // Quaternions of zero length or with a NaN are no rotation.
    let e = Orientation::quaternion([0.0; 4]).unwrap_err().to_string();
    assert!(e.contains("zero length"), "{e}");
    let e = Orientation::quaternion([1.0, f64::NAN, 0.0, 0.0])
        .unwrap_err()
        .to_string();
    assert!(e.contains("NaN is not a finite number"), "{e}");
}

/// The orientation error is exact to rounding near zero, where the arccosine of a rotation's
/// trace is not: a turn of 1e-9 rad reads as 1e-9 rad.
#[test]
fn tiny_orientation_errors_are_measured() {
    let q = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
    let p = [10.0, 20.0, 30.0];
    let turned = q * UnitQuaternion::from_euler_angles(1e-9, 0.0, 0.0);
    let markers = [0, 1, 2].map(|a| {
        let m: Vector3<f64> = Vector3::from(p) + turned * (100.0 * Vector3::<f64>::ith(a, 1.0));
        [m.x, m.y, m.z]
    });
    let e = Orientation::Full(q).error(p, markers);
    assert!((e - 1e-9).abs() < 1e-12, "{e}");
    let z = turned * Vector3::z();
    let axis = Orientation::pointing("z", [z.x, z.y, z.z]).unwrap();
    assert!(axis.error(p, markers) < 1e-12);
}
