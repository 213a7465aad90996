//! The PMP engine: time bases, the relaxation's promises (ends at τ, bell-shaped speed, limits
//! never crossed, frozen joints still), composite networks and the learnt body.

use crate::common;

use std::sync::Arc;

use bodyschema::kinematics::{Chain, builtin};
use bodyschema::pmp::preset::{self, Arms, ArmsAdmittance, Knowledge};
use bodyschema::pmp::*;
use bodyschema::schema::compiled::CompiledNetwork;
use bodyschema::schema::{Activation, Network, shipped};
use common::{finite_difference_jacobian, rng};
use rand::RngExt;

fn icub() -> Arc<bodyschema::kinematics::Model> {
    builtin::load("icub").unwrap()
}

fn right_arm(knowledge: &Knowledge, torso: bool) -> PmpNetwork {
    preset::two_arms(
        &icub(),
        Arms::Right,
        knowledge,
        ArmsAdmittance::default(),
        torso,
        &[],
    )
    .unwrap()
}

fn goal(net: &PmpNetwork, point: &str, target: [f64; 3]) -> Fields {
    Fields {
        attractors: vec![Attractor::new(net, point, target, Stiffness::Isotropic(1.0)).unwrap()],
        joint: JointField::default(),
    }
}

/// Palm position (mm) of the exact right arm + torso at `q`.
fn true_palm(q: &[f64]) -> [f64; 3] {
    let chain = Chain::named(icub(), "right_arm_torso")
        .unwrap()
        .with_points(&["r_palm"])
        .unwrap();
    let x = common::positions(&chain, q);
    [x[0] * 1e3, x[1] * 1e3, x[2] * 1e3]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn random_posture(net: &PmpNetwork, r: &mut rand_chacha::ChaCha8Rng) -> Vec<f64> {
    net.limits
        .iter()
        .map(|l| l.min + l.span() * r.random::<f64>())
        .collect()
}

#[test]
fn compiled_network_equals_the_network_and_finite_differences() {
    for (sizes, acts) in [
        (
            vec![10, 48, 55, 3],
            vec![Activation::Tanh, Activation::Tanh, Activation::Linear],
        ),
        (
            vec![6, 7, 3],
            vec![Activation::Logistic, Activation::Linear],
        ),
        (vec![5, 9, 6], vec![Activation::Tanh, Activation::Tanh]),
        (
            vec![10, 13, 7, 3],
            vec![Activation::Sin, Activation::Tanh, Activation::Linear],
        ),
        (vec![4, 6, 3], vec![Activation::Sin, Activation::Sin]),
    ] {
        let mut net = Network::new(&sizes, &acts, 3).unwrap();
        if sizes[0] == 5 || sizes[0] == 4 {
            // Pre-activations far into tanh's tails (|h| up to ~40) and across 0; for sin, many
            // periods (every quadrant of the range reduction).
            net.layers[0].weights *= 25.0;
        }
        let c = CompiledNetwork::new(&net);
        let (ni, no) = (sizes[0], *sizes.last().unwrap());
        let mut ws = c.workspace();
        let mut nws = net.workspace();
        let mut r = rng(1);
        for _ in 0..20 {
            let q: Vec<f64> = (0..ni).map(|_| r.random::<f64>() * 2.0 - 1.0).collect();
            let (mut x, mut xr) = (vec![0.0; no], vec![0.0; no]);
            let mut jac = vec![0.0; no * ni];
            c.jacobian(&mut ws, &q, &mut x, &mut jac);
            net.forward(&mut nws, &q, &mut xr);
            for k in 0..no {
                assert!(
                    (x[k] - xr[k]).abs() <= 1e-12 * (1.0 + xr[k].abs()),
                    "{sizes:?}"
                );
            }
            let fd =
                finite_difference_jacobian(|q, out| net.forward(&mut nws, q, out), &q, no, 1e-6);
            for k in 0..no {
                for i in 0..ni {
                    let (a, b) = (jac[k * ni + i], fd[(k, i)]);
                    assert!((a - b).abs() <= 1e-6 * (1.0 + b.abs()), "{sizes:?} {a} {b}");
                }
            }
        }
    }
}

#[test]
fn minimum_jerk_gain_integrates_gamma_and_diverges_at_tau() {
    let tb = TimeBase::minimum_jerk(2.0).unwrap();
    // ∫Γ dt by the midpoint rule equals the closed form away from τ.
    let (t0, t1) = (0.3, 1.6);
    let n = 200_000;
    let h = (t1 - t0) / n as f64;
    let num: f64 = (0..n)
        .map(|i| tb.gamma(t0 + (i as f64 + 0.5) * h) * h)
        .sum();
    assert!((num - tb.gain_integral(t0, t1)).abs() < 1e-6);
    assert!(tb.gain_integral(1.9, 2.0).is_infinite());
    assert!(tb.gamma(2.0).is_infinite());
    assert!(TimeBase::minimum_jerk(0.0).is_err());
    assert!(TimeBase::minimum_jerk(f64::NAN).is_err());
}

#[test]
fn neural_tbg_converges_in_finite_time() {
    for (beta, gamma) in [(0.5, 2.0), (0.75, 1.0), (0.9, 5.0)] {
        // The stop neuron alone is the terminal attractor: arrival at 1/(γ(1−β)).
        let tf = 1.0 / (gamma * (1.0 - beta));
        let arrival = NeuralTbg::stop_neuron_arrival(beta, gamma, tf / 1e5);
        assert!(
            (arrival - tf).abs() < 1e-3 * tf,
            "β {beta}: {arrival} vs {tf}"
        );
        // The two-neuron TBG reaches ξ = 1 at the predicted time and Γ diverges there.
        let tbg = NeuralTbg::new(beta, gamma, 1e-3).unwrap();
        let predicted = NeuralTbg::predicted_duration(beta, gamma, 1e-3);
        assert!(
            (tbg.duration() - predicted).abs() < 2e-3 * predicted,
            "β {beta}: {} vs {predicted}",
            tbg.duration()
        );
        let tb = TimeBase::Neural(tbg);
        assert_eq!(tb.xi(tb.duration()), 1.0);
        let xs: Vec<f64> = (0..=100)
            .map(|i| tb.xi(i as f64 * tb.duration() / 100.0))
            .collect();
        assert!(xs.windows(2).all(|w| w[1] >= w[0]), "ξ rises monotonically");
        assert!((xs[0] - 1e-3).abs() < 1e-15 && xs[100] == 1.0);
        assert!(
            tb.gain_integral(0.9 * tb.duration(), tb.duration())
                .is_infinite()
        );
    }
    assert!(NeuralTbg::new(1.0, 1.0, 1e-3).is_err());
    assert!(NeuralTbg::new(0.5, -1.0, 1e-3).is_err());
    assert!(NeuralTbg::new(0.5, 1.0, 0.0).is_err());
    // A rate so slow the motion would outlast the longest one allowed (600 s), or never end.
    for gamma in [1e-3, 1e-300] {
        let e = NeuralTbg::new(0.75, gamma, 1e-3).unwrap_err().to_string();
        assert!(e.contains("gamma") && e.contains("600"), "{e}");
    }
}

#[test]
fn relaxation_ends_at_tau_with_zero_speed_and_a_bell_shaped_profile() {
    let net = right_arm(&Knowledge::Exact, true);
    let q0 = preset::icub_start(&net);
    let target = true_palm(&common::deg(&[
        10.0, 0.0, 20.0, -40.0, 30.0, 10.0, 50.0, 0.0, 0.0, 0.0,
    ]));
    for time_base in [
        TimeBase::minimum_jerk(1.5).unwrap(),
        TimeBase::Neural(NeuralTbg::new(0.75, 4.0, 1e-3).unwrap()),
    ] {
        let params = RelaxParams {
            time_base: time_base.clone(),
            steps: 100,
            ..Default::default()
        };
        let mut relax = Relaxation::new(&net);
        let mut traj = Trajectory::default();
        let s = relax
            .relax(&goal(&net, "r_palm", target), &q0, &params, Some(&mut traj))
            .unwrap();
        assert_eq!(s.verdict, Verdict::Reached);
        assert!(s.residual_mm < 1e-2, "{}", s.residual_mm);
        let tau = time_base.duration();
        assert_eq!(*traj.t.last().unwrap(), tau);
        assert_eq!(traj.len(), 101);
        assert!(traj.q.iter().chain(&traj.x).all(|v| v.is_finite()));
        // Hand speed per interval.
        let speed: Vec<f64> = (1..traj.len())
            .map(|i| {
                dist(traj.point_at(i, 0), traj.point_at(i - 1, 0)) / (traj.t[i] - traj.t[i - 1])
            })
            .collect();
        let peak = speed.iter().cloned().fold(0.0, f64::max);
        let ipeak = speed.iter().position(|v| *v == peak).unwrap();
        assert!(
            speed[0] < 0.05 * peak && *speed.last().unwrap() < 0.05 * peak,
            "{speed:?}"
        );
        assert!(
            ipeak > 20 && ipeak < 80,
            "peak at interval {ipeak} of {}",
            speed.len()
        );
        // Rises to the peak, then falls (tolerating 1 % wiggles).
        for i in 1..speed.len() {
            if i <= ipeak {
                assert!(speed[i] >= speed[i - 1] - 0.01 * peak, "interval {i}");
            } else {
                assert!(speed[i] <= speed[i - 1] + 0.01 * peak, "interval {i}");
            }
        }
    }
}

#[test]
fn joint_limits_are_never_crossed_and_frozen_joints_never_move() {
    let net = right_arm(&Knowledge::Exact, false);
    let icub = bodyschema::kinematics::builtin::load("icub").unwrap();
    let torso: Vec<usize> = icub
        .two_arms()
        .unwrap()
        .torso
        .iter()
        .map(|j| net.joint_index(j).unwrap())
        .collect();
    let mut r = rng(5);
    let mut relax = Relaxation::new(&net);
    let mut traj = Trajectory::default();
    let params = RelaxParams {
        steps: 20,
        ..Default::default()
    };
    for _ in 0..200 {
        // Targets anywhere, reachable or not; starts anywhere (torso away from zero).
        let q0 = random_posture(&net, &mut r);
        let target = [
            r.random::<f64>() * 1400.0 - 700.0,
            r.random::<f64>() * 1400.0 - 700.0,
            r.random::<f64>() * 1400.0 - 700.0,
        ];
        relax
            .relax(&goal(&net, "r_palm", target), &q0, &params, Some(&mut traj))
            .unwrap();
        for i in 0..traj.len() {
            let q = traj.q_at(i);
            for (v, l) in q.iter().zip(&net.limits) {
                assert!(
                    *v >= l.min && *v <= l.max,
                    "{v} outside [{}, {}]",
                    l.min,
                    l.max
                );
            }
            for &t in &torso {
                assert_eq!(q[t], q0[t], "frozen torso joint moved");
            }
        }
    }
}

#[test]
fn torso_recruitment_reaches_what_the_arm_alone_cannot() {
    // A target in front and low, 30° of torso pitch away.
    let target = true_palm(&common::deg(&[
        45.0, 0.0, 30.0, -60.0, 30.0, 10.0, 40.0, 0.0, 0.0, 0.0,
    ]));
    let params = RelaxParams::default();
    let alone = right_arm(&Knowledge::Exact, false);
    let with = right_arm(&Knowledge::Exact, true);
    let q0 = preset::icub_start(&alone);
    let s_alone = Relaxation::new(&alone)
        .relax(&goal(&alone, "r_palm", target), &q0, &params, None)
        .unwrap();
    let s_with = Relaxation::new(&with)
        .relax(&goal(&with, "r_palm", target), &q0, &params, None)
        .unwrap();
    assert!(
        matches!(s_alone.verdict, Verdict::OutOfReach { residual_mm } if residual_mm > 20.0),
        "{s_alone:?}"
    );
    assert_eq!(s_with.verdict, Verdict::Reached, "{s_with:?}");
}

#[test]
fn both_hands_forces_add_in_the_shared_torso() {
    let net = preset::two_arms(
        &icub(),
        Arms::Both,
        &Knowledge::Exact,
        ArmsAdmittance::default(),
        true,
        &[],
    )
    .unwrap();
    assert_eq!(net.dof(), 17);
    let q0 = preset::icub_start(&net);
    // Mirror-symmetric goals: each hand pulls the torso's roll and yaw one way and the other hand
    // the other way; their sum leaves roll and yaw still while pitch moves both hands forward.
    let qr = common::deg(&[40.0, 0.0, 0.0, -50.0, 20.0, 10.0, 50.0, 0.0, 0.0, 0.0]);
    let right = true_palm(&qr);
    let left = [right[0], -right[1], right[2]];
    let fields = Fields {
        attractors: vec![
            Attractor::new(&net, "r_palm", right, Stiffness::Isotropic(1.0)).unwrap(),
            Attractor::new(&net, "l_palm", left, Stiffness::Isotropic(1.0)).unwrap(),
        ],
        joint: JointField::default(),
    };
    let mut relax = Relaxation::new(&net);
    let s = relax
        .relax(&fields, &q0, &RelaxParams::default(), None)
        .unwrap();
    assert_eq!(s.verdict, Verdict::Reached, "{s:?}");
    let q = relax.posture();
    let (pitch, roll, yaw) = (q[0], q[1], q[2]);
    assert!(pitch > 10f64.to_radians(), "pitch {pitch}");
    assert!(
        roll.abs() < 1e-6 && yaw.abs() < 1e-6,
        "roll {roll} yaw {yaw}"
    );
    // Mirrored joints give mirrored arms.
    for k in 0..7 {
        assert!((q[3 + k] - q[10 + k]).abs() < 1e-6, "joint {k}");
    }
    // One hand alone does turn the torso: the sum, not a copy, moves it.
    let one = Fields {
        attractors: vec![fields.attractors[0].clone()],
        joint: JointField::default(),
    };
    relax
        .relax(&one, &q0, &RelaxParams::default(), None)
        .unwrap();
    let q = relax.posture();
    assert!(
        q[1].abs() + q[2].abs() > 1e-3,
        "single-hand torso {:?}",
        &q[..3]
    );
}

#[test]
fn network_jacobian_equals_finite_differences() {
    let model = icub();
    for knowledge in [
        Knowledge::Exact,
        Knowledge::Schema(Box::new(shipped::load("icub-right_arm_torso").unwrap())),
    ] {
        let net = preset::two_arms(
            &model,
            Arms::Both,
            &knowledge,
            ArmsAdmittance::default(),
            true,
            &[],
        )
        .unwrap();
        let mut ws = net.workspace();
        let mut r = rng(2);
        for _ in 0..10 {
            let q = random_posture(&net, &mut r);
            net.eval(&mut ws, &q).unwrap();
            let jac = ws.jac.clone();
            let mut ws2 = net.workspace();
            let fd = finite_difference_jacobian(
                |q, out| {
                    net.positions(&mut ws2, q).unwrap();
                    out.copy_from_slice(&ws2.x);
                },
                &q,
                3 * net.n_points(),
                1e-6,
            );
            for (a, b) in jac.iter().zip(fd.iter()) {
                assert!((a - b).abs() <= 1e-4 * (1.0 + b.abs()), "{a} vs {b}");
            }
        }
    }
}

#[test]
fn learnt_schema_reaches_the_true_target_in_the_workspace() {
    let schema = shipped::load("icub-right_arm_torso").unwrap();
    let net = right_arm(&Knowledge::Schema(Box::new(schema)), true);
    let q0 = preset::icub_start(&net);
    let mut r = rng(9);
    let mut relax = Relaxation::new(&net);
    let mut sq = 0.0;
    let mut n = 0;
    while n < 100 {
        let q = random_posture(&net, &mut r);
        let t = true_palm(&q);
        // The training box (mm).
        let inside = [(-440.0, -165.0), (-50.0, 150.0), (-37.0, 83.0)]
            .iter()
            .zip(t)
            .all(|((lo, hi), v)| v > *lo && v < *hi);
        if !inside {
            continue;
        }
        let s = relax
            .relax(&goal(&net, "r_palm", t), &q0, &RelaxParams::default(), None)
            .unwrap();
        assert_eq!(s.verdict, Verdict::Reached);
        sq += dist(true_palm(relax.posture()), t).powi(2);
        n += 1;
    }
    let rmse = (sq / n as f64).sqrt();
    assert!(rmse < 1.5, "RMSE against the true body {rmse} mm");
}

#[test]
fn bad_goals_and_postures_are_errors_naming_the_value() {
    let net = right_arm(&Knowledge::Exact, true);
    let e = Attractor::new(
        &net,
        "r_palm",
        [0.0, f64::NAN, 0.0],
        Stiffness::Isotropic(1.0),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("NaN") && e.contains("r_palm"), "{e}");
    let e = Attractor::new(&net, "nose", [0.0; 3], Stiffness::Isotropic(1.0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nose") && e.contains("r_palm"), "{e}");
    let e = Attractor::new(&net, "r_palm", [0.0; 3], Stiffness::Isotropic(-1.0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("positive definite"), "{e}");
    let mut q0 = preset::icub_start(&net);
    q0[3] = 3.0;
    let e = Relaxation::new(&net)
        .relax(
            &goal(&net, "r_palm", [0.0; 3]),
            &q0,
            &RelaxParams::default(),
            None,
        )
        .unwrap_err()
        .to_string();
    assert!(e.contains("r_shoulder_pitch"), "{e}");
    let bad = RelaxParams {
        steps: 0,
        ..Default::default()
    };
    assert!(bad.validate().unwrap_err().to_string().contains("steps"));
}

#[test]
fn imagined_restarts_keep_frozen_joints_where_the_start_holds_them() {
    // The arm alone (torso frozen) toward a far, low target it cannot reach: every restart
    // posture draws the torso at random, but the torso may not move, so it stays at the start.
    let net = right_arm(&Knowledge::Exact, false);
    let q0 = preset::icub_start(&net);
    let fields = goal(&net, "r_palm", [-420.0, 24.0, -30.0]);
    let restarts = net.random_postures(10, 3);
    let mut r = Relaxation::new(&net);
    let mut best = Vec::new();
    let (s, used, _) = r
        .relax_with_restarts(&fields, &q0, &RelaxParams::default(), &restarts, &mut best)
        .unwrap();
    assert!(used > 0, "the start alone should not reach it");
    assert!(s.verdict != Verdict::Reached, "{s:?}");
    for (k, a) in net.admittance.iter().enumerate() {
        if *a == 0.0 {
            assert_eq!(
                r.posture()[k],
                q0[k],
                "frozen joint {} moved",
                net.joints[k]
            );
        }
    }
    // With the torso recruited the same target is reached.
    let net = right_arm(&Knowledge::Exact, true);
    let fields = goal(&net, "r_palm", [-420.0, 24.0, -30.0]);
    let mut r = Relaxation::new(&net);
    let (s, _, _) = r
        .relax_with_restarts(&fields, &q0, &RelaxParams::default(), &restarts, &mut best)
        .unwrap();
    assert_eq!(s.verdict, Verdict::Reached);
    // A restart of the wrong length is refused, by name.
    let frozen = right_arm(&Knowledge::Exact, false);
    let fields = goal(&frozen, "r_palm", [-420.0, 24.0, -30.0]);
    let mut r = Relaxation::new(&frozen);
    let e = r
        .relax_with_restarts(
            &fields,
            &q0,
            &RelaxParams::default(),
            &[vec![0.0; 3]],
            &mut best,
        )
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("restart 0") && e.contains("3 joint values"),
        "{e}"
    );
}

/// A relaxation given a deadline stops at it with an error, and one with a deadline it does not
/// reach gives the same result as one without.
#[test]
fn a_deadline_stops_a_relaxation_and_otherwise_changes_nothing() {
    use std::time::{Duration, Instant};
    let net = right_arm(&Knowledge::Exact, true);
    let q0 = preset::icub_start(&net);
    let far = goal(&net, "r_palm", [-3000.0, 200.0, 100.0]);
    let long = RelaxParams {
        steps: 1_000_000,
        deadline: Some(Instant::now() + Duration::from_millis(30)),
        ..Default::default()
    };
    let t = Instant::now();
    let e = Relaxation::new(&net)
        .relax(&far, &q0, &long, None)
        .unwrap_err();
    assert!(matches!(e, bodyschema::Error::DeadlinePassed), "{e}");
    assert!(
        t.elapsed() < Duration::from_millis(500),
        "{:?}",
        t.elapsed()
    );
    let near = goal(&net, "r_palm", [-300.0, 120.0, 20.0]);
    let free = RelaxParams::default();
    let bounded = RelaxParams {
        deadline: Some(Instant::now() + Duration::from_secs(60)),
        ..Default::default()
    };
    let mut a = Relaxation::new(&net);
    let mut b = Relaxation::new(&net);
    let sa = a.relax(&near, &q0, &free, None).unwrap();
    let sb = b.relax(&near, &q0, &bounded, None).unwrap();
    assert_eq!(sa, sb);
    assert_eq!(a.posture(), b.posture());
    // Restarts stop at the deadline too.
    let past = RelaxParams {
        deadline: Some(Instant::now()),
        ..Default::default()
    };
    let restarts = vec![q0.clone(); 50];
    let e = Relaxation::new(&net)
        .relax_with_restarts(&far, &q0, &past, &restarts, &mut Vec::new())
        .unwrap_err();
    assert!(matches!(e, bodyschema::Error::DeadlinePassed), "{e}");
}
