//! Paths of nearby pose goals followed on one branch (`Body::reach_pose_path`), and a redundant
//! arm's rest posture held within its null space (`Body::set_pose_rest`). The paths are the
//! description's hand poses along a straight joint-space segment, so one continuous solution
//! exists and is known.

use crate::common;
use crate::pose::{fk_errors, hand_pose};
use rand::RngExt;

use bodyschema::body::{Body, PathBreak, PoseGoal, on_branch};
use bodyschema::pmp::orientation::Orientation;
use nalgebra::Vector3;

fn goal_at(body: &Body, q: &[f64]) -> PoseGoal {
    let p = hand_pose(body, q);
    PoseGoal {
        position_m: p.translation.vector.into(),
        orientation: Orientation::Full(p.rotation),
    }
}

/// A random posture in the middle 80 % of every range, and one `span` rad away along a random
/// direction (clamped to that band).
fn segment(body: &Body, span: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut r = common::rng(seed);
    let inner = |l: &(f64, f64), u: f64| l.0 + (l.1 - l.0) * (0.1 + 0.8 * u);
    let lims = body.limits();
    let a: Vec<f64> = lims.iter().map(|l| inner(l, r.random::<f64>())).collect();
    let d: Vec<f64> = (0..a.len()).map(|_| r.random::<f64>() - 0.5).collect();
    let norm = d.iter().map(|v| v * v).sum::<f64>().sqrt();
    let b = a
        .iter()
        .zip(&d)
        .zip(&lims)
        .map(|((a, d), l)| (a + span * d / norm).clamp(inner(l, 0.0), inner(l, 1.0)))
        .collect();
    (a, b)
}

/// The hand's poses along the joint segment a → b, sampled so the hand moves at most `step_m`
/// between goals (measured on a fine sampling first).
fn path(body: &Body, a: &[f64], b: &[f64], step_m: f64) -> Vec<PoseGoal> {
    let at = |s: f64| -> Vec<f64> { a.iter().zip(b).map(|(x, y)| x + s * (y - x)).collect() };
    let fine = 400;
    let longest = (0..fine)
        .map(|i| {
            let p = hand_pose(body, &at(i as f64 / fine as f64))
                .translation
                .vector;
            let q = hand_pose(body, &at((i + 1) as f64 / fine as f64))
                .translation
                .vector;
            (p - q).norm()
        })
        .fold(0.0, f64::max);
    let n = ((longest * fine as f64 / step_m).ceil() as usize).max(2);
    (0..=n)
        .map(|i| goal_at(body, &at(i as f64 / n as f64)))
        .collect()
}

fn bodies() -> Vec<(&'static str, Body)> {
    let fixtures = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/urdf");
    vec![
        (
            "UR5",
            Body::urdf(format!("{fixtures}/ur5.urdf"), "base_link", "tool0"),
        ),
        (
            "Panda",
            Body::urdf(
                format!("{fixtures}/panda.urdf"),
                "panda_link0",
                "panda_link8",
            ),
        ),
        ("iCub", Body::builtin("icub").chain("right_arm_torso")),
    ]
    .into_iter()
    .map(|(n, b)| (n, b.exact().pose_goals(0.1).build().unwrap()))
    .collect()
}

/// Along a path with a continuous solution, every goal is reached to the pose tolerance by FK of
/// the joints returned, within the limits, and no step moves a joint by more than the branch
/// rule allows; the largest step stays near what the generating segment itself moves. A
/// redundant arm held toward a rest posture within its null space stays on one branch too.
#[test]
fn a_smooth_pose_path_is_followed_on_one_branch() {
    let mut cases = Vec::new();
    for (k, (name, body)) in bodies().into_iter().enumerate() {
        let redundant = body.dof() > 6;
        let mid: Vec<f64> = body.limits().iter().map(|(a, b)| 0.5 * (a + b)).collect();
        cases.push((k, name, body, false));
        if redundant {
            let (_, mut held) = bodies().remove(k);
            held.set_pose_rest(Some(&mid)).unwrap();
            cases.push((k, name, held, true));
        }
    }
    for (k, name, body, rest) in cases {
        let mut complete = 0;
        let trials = 4;
        for t in 0..trials {
            let (a, b) = segment(&body, 0.8, 100 + 10 * k as u64 + t);
            let goals = path(&body, &a, &b, 4e-3);
            let out = body.reach_pose_path(&goals, &a).unwrap();
            for (g, s) in goals.iter().zip(&out.steps) {
                let q = &s.reach.reach.q;
                assert!(
                    q.iter()
                        .zip(body.limits())
                        .all(|(v, (lo, hi))| *v >= lo && *v <= hi)
                );
                let (d, r) = fk_errors(&body, g, q);
                assert!(d <= 1e-5 && r <= 1e-5, "{name}: {d} m, {r} rad");
                assert!(on_branch(s.jump_rad, s.required_rad));
            }
            // The generating segment moves every joint by at most 0.8 rad over the path.
            let step = 0.8 / (goals.len() - 1) as f64;
            let worst = out.steps.iter().map(|s| s.jump_rad).fold(0.0, f64::max);
            eprintln!(
                "{name} (rest {rest}) path {t}: {} goals, {} followed, largest joint step {:.4} rad \
                 (segment's {:.4}), {:?}",
                goals.len(),
                out.steps.len(),
                worst,
                step,
                out.broken
            );
            if out.complete() {
                assert_eq!(out.steps.len(), goals.len());
                complete += 1;
            }
            if !rest {
                assert!(worst <= 2.0 * step, "{name}: {worst} rad in one step");
            }
        }
        // Each path has a continuous solution; one may still pass too near a singular posture.
        assert!(complete >= trials - 1, "{name}: {complete} of {trials}");
    }
}

/// A straight line that leaves the workspace breaks where the arm runs out of reach, and says
/// so: the goals before it are reached, the break names the first goal that is not.
#[test]
fn a_path_out_of_reach_says_where_it_breaks() {
    let (_, body) = bodies().remove(0);
    let (a, _) = segment(&body, 0.0, 7);
    let g0 = goal_at(&body, &a);
    let p = Vector3::from(g0.position_m);
    let out_dir = Vector3::new(p.x, p.y, 0.0).normalize();
    let goals: Vec<PoseGoal> = (0..400)
        .map(|i| PoseGoal {
            position_m: (p + out_dir * (i as f64 * 4e-3)).into(),
            ..g0
        })
        .collect();
    let out = body.reach_pose_path(&goals, &a).unwrap();
    let Some(PathBreak::Unreached {
        goal,
        position_error_m,
        ..
    }) = &out.broken
    else {
        panic!("{:?}", out.broken)
    };
    eprintln!(
        "UR5 straight out: breaks at goal {goal} ({} mm along), {position_error_m} m off",
        *goal as f64 * 4.0
    );
    assert!(*goal > 0 && *goal < goals.len());
    assert_eq!(out.steps.len(), *goal);
    assert!(out.steps.iter().all(|s| s.reach.reach.reached()));
    // The UR5 reaches about 0.85 m from its shoulder: the line runs out within its 1.6 m.
    assert!(*position_error_m > 1e-5);
    let text = out.broken.as_ref().unwrap().to_string();
    assert!(text.contains(&format!("goal {goal}")), "{text}");
}

/// With a rest posture, a redundant arm's pose reaches end nearer it, still within the pose
/// tolerance; a six-axis arm, with no null space, ends where it would without one.
#[test]
fn a_rest_posture_is_held_within_the_null_space() {
    for (name, mut body) in bodies() {
        let lims = body.limits();
        let rest: Vec<f64> = lims.iter().map(|(lo, hi)| 0.5 * (lo + hi)).collect();
        let mut r = common::rng(5);
        let goals: Vec<PoseGoal> = (0..20)
            .map(|_| goal_at(&body, &common::random_posture(body.chain(), &mut r)))
            .collect();
        let free = body.reach_pose(&goals).unwrap();
        body.set_pose_rest(Some(&rest)).unwrap();
        let held = body.reach_pose(&goals).unwrap();
        let dist = |q: &[f64]| {
            q.iter()
                .zip(&rest)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let (mut nearer, mut both, mut moved) = (0, 0, 0.0f64);
        for ((g, f), h) in goals.iter().zip(&free).zip(&held) {
            if !(f.reach.reached() && h.reach.reached()) {
                continue;
            }
            both += 1;
            let (d, a) = fk_errors(&body, g, &h.reach.q);
            assert!(d <= 1e-5 && a <= 1e-5, "{name}: {d} m, {a} rad");
            assert!(dist(&h.reach.q) <= dist(&f.reach.q) + 1e-9, "{name}");
            nearer += usize::from(dist(&h.reach.q) < dist(&f.reach.q) - 1e-3);
            moved = moved.max(dist(&h.reach.q) - dist(&f.reach.q)).max(
                f.reach
                    .q
                    .iter()
                    .zip(&h.reach.q)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max),
            );
        }
        eprintln!("{name}: {nearer} of {both} nearer the rest posture; largest move {moved}");
        assert!(both >= 16, "{name}: {both}");
        if name == "UR5" {
            assert!(moved < 1e-4, "UR5 moved {moved} rad with no null space");
        } else {
            assert!(nearer >= both * 3 / 4, "{name}: {nearer} of {both}");
        }
    }
}

/// A rest posture that does not fit the body, and an empty path, are refused by name.
#[test]
fn bad_rest_postures_and_empty_paths_are_refused() {
    let (_, mut body) = bodies().remove(1);
    let e = body.set_pose_rest(Some(&[0.0; 3])).unwrap_err().to_string();
    assert!(e.contains("rest posture") && e.contains("3 values"), "{e}");
    let mut q = body.start().to_vec();
    q[0] = 10.0;
    let e = body.set_pose_rest(Some(&q)).unwrap_err().to_string();
    assert!(
        e.contains("rest posture") && e.contains("panda_joint1"),
        "{e}"
    );
    q[0] = f64::NAN;
    assert!(body.set_pose_rest(Some(&q)).is_err());
    assert!(body.pose_rest().is_none());
    let e = body
        .reach_pose_path(&[], body.start())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no goal"), "{e}");
}
