//! An MLP learns the hand's three markers beside the hand point (`train --pose-markers`), and
//! a body built for pose goals on that schema turns the true hand toward the goal.

use crate::common::{chain, rng};
use bodyschema::body::{Body, PoseGoal};
use bodyschema::kinematics::Limits;
use bodyschema::pmp::orientation::Orientation;
use bodyschema::schema::learn::{KindSettings, LearnRequest, MlpSettings, learn};
use bodyschema::schema::source::{Babbling, DataSource};
use bodyschema::schema::train::Method;
use bodyschema::schema::{Activation, Schema};
use nalgebra::Isometry3;
use rand::RngExt;

/// ±30° about the middle of each joint's limits: a small network learns it in a second.
fn ranges() -> Vec<Limits> {
    chain("staubli-tx90l", "arm")
        .limits()
        .iter()
        .map(|l| Limits {
            min: l.mid() - 30f64.to_radians(),
            max: l.mid() + 30f64.to_radians(),
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn an_mlp_with_the_hands_markers_takes_pose_goals() {
    let lever = 0.1;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tx90-pose.safetensors");
    let request = LearnRequest {
        source: DataSource::Babble(Babbling {
            points: vec!["tcp".into()],
            samples: Some(2000),
            ranges: Some(ranges()),
            pose_markers_m: Some(lever),
            ..Babbling::new(chain("staubli-tx90l", "arm"))
        }),
        settings: KindSettings::Mlp(MlpSettings {
            hidden: Some(vec![24]),
            activations: Some(vec![Activation::Sin]),
            method: Some(Method::Lm),
            lm_epochs: Some(60),
            // JᵀJ on a few hundred samples per epoch keeps the test within seconds.
            curvature_samples: Some(300),
            max_fail: Some(100),
            ..MlpSettings::default()
        }),
        out: out.clone(),
        command: None,
    };
    let learnt = learn(&request, &mut |_| true).unwrap();
    let schema = Schema::load(&out).unwrap();
    assert_eq!(schema.points(), ["tcp", "tcp+x", "tcp+y", "tcp+z"]);
    assert_eq!(schema.meta.training.pose_markers_m, Some(lever));
    let score = learnt.score.unwrap().rmse_mm;
    assert!(score < 5.0, "{score} mm over the babbling ranges");

    // Markers placed at another lever than the schema learnt are refused, naming both.
    let err = Body::builtin("staubli-tx90l")
        .chain("arm")
        .schema_file(&out)
        .pose_goals(0.05)
        .build()
        .err()
        .expect("a lever the schema did not learn")
        .to_string();
    assert!(
        err.contains("0.05 m") && err.contains("0.1 m away"),
        "{err}"
    );
    let body = Body::builtin("staubli-tx90l")
        .chain("arm")
        .schema_file(&out)
        .pose_goals(lever)
        .restarts(0)
        .build()
        .unwrap();
    // Goals: the true hand's poses at random postures in the learnt ranges.
    let truth = body.chain();
    let mut ws = truth.workspace();
    let mut poses = vec![Isometry3::identity(); truth.n_points()];
    let mut hand = |q: &[f64]| {
        truth.poses(&mut ws, q, &mut poses).unwrap();
        poses[0]
    };
    let start = hand(body.start());
    let mut r = rng(7);
    let goals: Vec<PoseGoal> = (0..16)
        .map(|_| {
            let q: Vec<f64> = ranges()
                .iter()
                .map(|l| l.min + (l.max - l.min) * r.random::<f64>())
                .collect();
            let p = hand(&q);
            PoseGoal {
                position_m: p.translation.vector.into(),
                orientation: Orientation::Full(p.rotation),
            }
        })
        .collect();
    let before_deg: Vec<f64> = goals
        .iter()
        .map(|g| match g.orientation {
            Orientation::Full(q) => start.rotation.angle_to(&q).to_degrees(),
            _ => unreachable!(),
        })
        .collect();
    let before_mm: Vec<f64> = goals
        .iter()
        .map(|g| (start.translation.vector - nalgebra::Vector3::from(g.position_m)).norm() * 1e3)
        .collect();
    let reached = body.reach_pose(&goals).unwrap();
    let after_deg: Vec<f64> = reached
        .iter()
        .map(|r| r.true_orientation_error_rad.to_degrees())
        .collect();
    let after_mm: Vec<f64> = reached
        .iter()
        .zip(&goals)
        .map(|(r, g)| r.reach.true_miss_m(g.position_m) * 1e3)
        .collect();
    let (b, a) = (median(before_deg.clone()), median(after_deg));
    let (bm, am) = (median(before_mm), median(after_mm));
    eprintln!("true hand: {b:.1}° and {bm:.0} mm before, {a:.2}° and {am:.2} mm after (medians)");
    // The schema's few-mm error (about 1.5° over the lever) bounds how close the true hand
    // gets: a quarter of the start's error leaves room for that whatever the seeds.
    assert!(b > 10.0, "the goals must ask for a turn: {b}°");
    assert!(a < 0.25 * b, "orientation: {a}° after, {b}° before");
    assert!(am < 0.1 * bm, "position: {am} mm after, {bm} mm before");
    let improved = reached
        .iter()
        .zip(&before_deg)
        .filter(|(r, b)| r.true_orientation_error_rad.to_degrees() < 0.5 * **b)
        .count();
    assert!(
        improved >= 14,
        "{improved} of 16 goals turned at least halfway"
    );
}

/// `train --pose-markers` on the command line: the lever is checked, the markers are learnt.
#[test]
fn train_pose_markers_learns_the_markers_and_checks_its_lever() {
    use std::process::Command;
    let exe = env!("CARGO_BIN_EXE_bodyschema");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c.safetensors");
    let o = Command::new(exe)
        .args([
            "train",
            "staubli-tx90l",
            "--points",
            "tcp",
            "--samples",
            "500",
        ])
        .args(["--pose-markers", "0.1", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = Schema::load(&out).unwrap();
    assert_eq!(s.points(), ["tcp", "tcp+x", "tcp+y", "tcp+z"]);
    for (lever, extra, needle) in [
        (
            "20",
            &[][..],
            "--pose-markers 20: give a marker lever in (0.001, 10] m",
        ),
        ("nan", &[][..], "--pose-markers NaN"),
        (
            "0.1",
            &["--points", "tcp,flange"][..],
            "the markers go on one hand point",
        ),
        (
            "0.1",
            &["--data", "x.csv"][..],
            "cannot be used with --data",
        ),
    ] {
        let bad = dir.path().join("bad.safetensors");
        let o = Command::new(exe)
            .args(["train", "staubli-tx90l", "--pose-markers", lever])
            .args(extra)
            .arg("--out")
            .arg(&bad)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(needle), "{needle}: {err}");
        assert!(!bad.exists());
    }
}

/// Report scale, run by hand (not in `cargo test`): full-pose success and µs per reach of a
/// TX90L schema learnt with `train --pose-markers 0.1`, beside the exact body on the same goals
/// (the true hand's poses at random postures in the schema's babbling ranges).
/// `POSE_SCHEMA=FILE POSE_GOALS=500 POSE_RESTARTS=20 cargo test --release --test core pose_mlp::measure -- --ignored --nocapture`
#[test]
#[ignore]
fn measure_pose_goals_with_a_learnt_schema() {
    let path = std::env::var("POSE_SCHEMA").expect("POSE_SCHEMA=the schema file");
    let n: usize = std::env::var("POSE_GOALS").map_or(500, |v| v.parse().unwrap());
    let restarts: usize = std::env::var("POSE_RESTARTS").map_or(20, |v| v.parse().unwrap());
    let schema = Schema::load(std::path::Path::new(&path)).unwrap();
    let arm = chain("staubli-tx90l", "arm");
    let ranges: Vec<Limits> = schema
        .meta
        .training
        .joint_ranges()
        .map_or_else(|| arm.limits().to_vec(), <[Limits]>::to_vec);
    let build =
        |b: bodyschema::body::BodyBuilder| b.pose_goals(0.1).restarts(restarts).build().unwrap();
    let bodies = [
        (
            "exact",
            build(Body::builtin("staubli-tx90l").chain("arm").exact()),
        ),
        (
            "MLP",
            build(
                Body::builtin("staubli-tx90l")
                    .chain("arm")
                    .schema_file(&path),
            ),
        ),
    ];
    let truth = bodies[0].1.chain();
    let mut ws = truth.workspace();
    let mut poses = vec![Isometry3::identity(); truth.n_points()];
    let mut r = rng(3);
    let goals: Vec<PoseGoal> = (0..n)
        .map(|_| {
            let q: Vec<f64> = ranges
                .iter()
                .map(|l| l.min + (l.max - l.min) * r.random::<f64>())
                .collect();
            truth.poses(&mut ws, &q, &mut poses).unwrap();
            PoseGoal {
                position_m: poses[0].translation.vector.into(),
                orientation: Orientation::Full(poses[0].rotation),
            }
        })
        .collect();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    println!(
        "{n} full-pose goals in the ranges of {path} ({}), {restarts} restarts\n\
         | body | ≤ 1 mm, 1° | ≤ 5 mm, 5° | median error | median µs | p90 µs | mean restarts |\n\
         |---|---|---|---|---|---|---|",
        schema.summary()
    );
    for (name, body) in &bodies {
        let reached = body.reach_pose(&goals).unwrap();
        let mut us: Vec<f64> = goals
            .iter()
            .map(|g| {
                let t = std::time::Instant::now();
                one.install(|| body.reach_pose(std::slice::from_ref(g)))
                    .unwrap();
                t.elapsed().as_secs_f64() * 1e6
            })
            .collect();
        us.sort_by(f64::total_cmp);
        let within = |mm, deg| {
            reached
                .iter()
                .zip(&goals)
                .filter(|(r, g)| r.within(g, mm, deg))
                .count() as f64
                * 100.0
                / n as f64
        };
        let mm = median(
            reached
                .iter()
                .zip(&goals)
                .map(|(r, g)| r.reach.true_miss_m(g.position_m) * 1e3)
                .collect(),
        );
        let deg = median(
            reached
                .iter()
                .map(|r| r.true_orientation_error_rad.to_degrees())
                .collect(),
        );
        let restarts = reached.iter().map(|r| r.reach.restarts as f64).sum::<f64>() / n as f64;
        println!(
            "| {name} | {:.1} % | {:.1} % | {mm:.2} mm, {deg:.2}° | {:.0} | {:.0} | {restarts:.2} |",
            within(1.0, 1.0),
            within(5.0, 5.0),
            us[n / 2],
            us[n * 9 / 10]
        );
    }
}
