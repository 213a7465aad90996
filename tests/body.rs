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
    assert!(err.contains("1000000000 Hz"), "{err}");
}
