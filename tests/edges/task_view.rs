//! The 3D view of a task run (`bodyschema task ... --view`): every step's recorded motion replays
//! what the task did, and the page carries the scene, the fuse's path and the arms' anticipated
//! closest approach. No browser: the view's data is checked against the kinematics.

use std::process::Command;

use bodyschema::kinematics::{Model, builtin};
use bodyschema::tasks::assembly::pair::Schedule;
use bodyschema::tasks::assembly::{AssemblyOutcome, Step, Workcell};
use bodyschema::tasks::scene::Scene;
use bodyschema::view::View;
use bodyschema::view::assembly::{self, EXECUTED, FIRST_PLAN};
use nalgebra::{Isometry3, Point3, Translation3};

fn run(scene: &Scene, schema: Option<&str>, seed: u64) -> (Workcell, AssemblyOutcome, View) {
    let schema = schema.map(|s| bodyschema::schema::shipped::load(s).unwrap());
    let cell = Workcell::for_scene(scene, schema.as_ref()).unwrap();
    let o = cell.run(scene, seed, &cell.params()).unwrap();
    let v = assembly::view(scene, &cell, &o, "test").unwrap();
    (cell, o, v)
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Where `frame` (at `offset_mm` in it) is at the step's last posture, the other joints at
/// home, in the world of `base_mm` (mm).
fn point_at_end(
    model: &Model,
    base_mm: &Isometry3<f64>,
    step: &Step,
    frame: &str,
    offset_mm: [f64; 3],
) -> [f64; 3] {
    let mut posture = model.home();
    let last = step.motion.q.last().unwrap();
    for (name, v) in step.motion.joints.iter().zip(last) {
        posture[model.joint_index(name).unwrap()] = *v;
    }
    let mut poses = vec![Isometry3::identity(); model.joints.len()];
    model.forward_joints(&posture, &mut poses);
    let f = model.frame_index(frame).unwrap();
    let o = Point3::new(offset_mm[0], offset_mm[1], offset_mm[2]) * 1e-3;
    let p = model.frame_pose(f, &poses) * o;
    let w = base_mm * Point3::new(p.x * 1e3, p.y * 1e3, p.z * 1e3);
    [w.x, w.y, w.z]
}

/// What every view of a run must show, for the cell's robots at `bases` with hands `hands`.
fn check(scene: &Scene, o: &AssemblyOutcome, v: &View, bases: &[Isometry3<f64>]) {
    let model = builtin::load(&scene.robot).unwrap();
    assert!(o.pick && o.insertion, "{:?}", o.failure);
    let grasp = o.grasp.clone().expect("the fuse was grasped");
    let mut ends = vec![f64::NEG_INFINITY; bases.len()];
    for s in &o.steps {
        let m = &s.motion;
        // A few tens of samples, times increasing, one posture each.
        assert!(
            (1..=60).contains(&m.q.len()) && m.q.len() == m.t_s.len(),
            "{}: {} postures at {} times",
            s.name,
            m.q.len(),
            m.t_s.len()
        );
        assert!(
            m.t_s.windows(2).all(|w| w[1] > w[0]),
            "{}: {:?}",
            s.name,
            m.t_s
        );
        // One arm moves one step at a time.
        assert!(m.t_s[0] >= ends[m.robot] - 1e-9, "{} overlaps", s.name);
        ends[m.robot] = m.end_s();
        // Within the model's joint limits, every sample.
        for q in &m.q {
            assert_eq!(q.len(), m.joints.len());
            for (name, v) in m.joints.iter().zip(q) {
                let j = &model.joints[model.joint_index(name).unwrap()];
                if let Some(l) = j.limits {
                    assert!(
                        *v >= l.min - 1e-9 && *v <= l.max + 1e-9,
                        "{}: {name} = {v} outside [{}, {}]",
                        s.name,
                        l.min,
                        l.max
                    );
                }
            }
        }
        // The last posture puts the hand where the step's true path ends: exactly after a
        // relaxation, within a few mm after a perception loop (its last look may precede its
        // last move). The loops' paths are the fuse's, held by the grasp from the pick on.
        let frame = match (scene.pusher.is_some(), m.arm.starts_with("left")) {
            (true, _) => "tcp",
            (false, true) => "l_palm",
            (false, false) => "r_palm",
        };
        let looped = s.name.contains("loop");
        let offset = if looped && m.t_s[0] >= grasp.at_s {
            grasp.fuse_in_hand_mm
        } else {
            [0.0; 3]
        };
        let at = point_at_end(&model, &bases[m.robot], s, frame, offset);
        let want = *s.palm_path.last().unwrap();
        let tol = if looped { 5.0 } else { 1e-3 };
        assert!(
            dist(at, want) <= tol,
            "{}: the hand ends {:.4} mm from its true path's end",
            s.name,
            dist(at, want)
        );
        // The page draws that posture at the step's end.
        let id = bodyschema::view::RobotId(m.robot);
        let drawn = assembly::posture_at(v, id, EXECUTED, m.end_s());
        for (name, q) in m.joints.iter().zip(m.q.last().unwrap()) {
            let j = model.joint_index(name).unwrap();
            assert!((drawn[j] - q).abs() < 1e-5, "{}: {name}", s.name);
        }
    }
    // The hand reaching the fuse: within a few mm of the grasp point.
    let close = o
        .steps
        .iter()
        .find(|s| s.name.starts_with("close in on the fuse"))
        .unwrap();
    let fuse = scene.fuse_center();
    let h = if scene.pusher.is_some() { 0.0 } else { 40.0 };
    let frame = if scene.pusher.is_some() {
        "tcp"
    } else {
        "r_palm"
    };
    let palm = point_at_end(&model, &bases[0], close, frame, [0.0; 3]);
    assert!(
        dist(palm, [fuse[0], fuse[1], fuse[2] + h]) < 8.0,
        "{palm:?}"
    );
    assert!((close.motion.end_s() - grasp.at_s).abs() < 1e-9);
    // Every motion and path on the page runs forward in time.
    for m in &v.motions {
        assert!(m.t.windows(2).all(|w| w[1] >= w[0]));
    }
    // The carried fuse ends in the hole, as the outcome judged it.
    let fuse_path = v
        .paths
        .iter()
        .find(|p| p.label.starts_with("fuse"))
        .unwrap();
    let n = fuse_path.points.len();
    let end = [
        fuse_path.points[n - 3] * 1e3,
        fuse_path.points[n - 2] * 1e3,
        fuse_path.points[n - 1] * 1e3,
    ];
    let mut ended = scene.clone();
    if let Some(b) = o.box_end_mm {
        ended.fuse_box.position_mm = b;
    }
    let hole = ended.hole();
    let off = (end[0] - hole[0]).hypot(end[1] - hole[1]);
    assert!(
        (off - o.insertion_error_mm).abs() < 0.01,
        "fuse path ends {off} mm off, the outcome says {}",
        o.insertion_error_mm
    );
    // The fuse itself moves: it stands where the scene puts it until the grasp, then goes with
    // the hand and ends where the outcome's true fuse does (the insertion error off the hole).
    let solid = |label: &str| {
        v.solids
            .iter()
            .find(|s| s.label.starts_with(label))
            .unwrap_or_else(|| panic!("no solid '{label}'"))
    };
    let fuse_solid = solid("fuse (carried)");
    let track = fuse_solid.track.as_ref().expect("the fuse moves");
    let (first, last) = (track.t[0], *track.t.last().unwrap());
    assert!((first - grasp.at_s).abs() < 1e-9, "carried from {first}");
    let insert = o.steps.iter().rev().find(|s| s.name == "insert").unwrap();
    assert!(
        (last - insert.motion.end_s()).abs() < 1e-9,
        "carried until {last}"
    );
    let mm = |p: [f64; 3]| [p[0] * 1e3, p[1] * 1e3, p[2] * 1e3];
    let fuse_height = scene.fuse.height_mm;
    let at_start = mm(fuse_solid.position_at(0.0));
    assert!(
        dist(at_start, [fuse[0], fuse[1], fuse[2] - 0.5 * fuse_height]) < 1e-3,
        "{at_start:?}"
    );
    let at_end = mm(fuse_solid.centre_at(last + 10.0));
    let off = (at_end[0] - hole[0]).hypot(at_end[1] - hole[1]);
    assert!(
        (off - o.insertion_error_mm).abs() < 0.01,
        "the moving fuse ends {off} mm off, the outcome says {}",
        o.insertion_error_mm
    );
    assert!(dist(at_end, end) < 1e-3);
    // It turns as the hand does: at each sample its turn is the hand frame's rotation then
    // less its rotation at the grasp (upright there), and its centre is the grasp's point in
    // the hand, both from the model's own forward kinematics.
    let turns = track.rotation.as_ref().expect("the carried fuse turns");
    assert_eq!(turns.len(), 4 * track.t.len());
    let hand_at = |t: f64| {
        let posture = assembly::posture_at(v, bodyschema::view::RobotId(0), EXECUTED, t);
        let mut poses = vec![Isometry3::identity(); model.joints.len()];
        model.forward_joints(&posture, &mut poses);
        let f = model.frame_index(&grasp.hand).unwrap();
        let h = model.frame_pose(f, &poses);
        // World (mm) <- hand.
        bases[0] * Isometry3::from_parts(Translation3::from(h.translation.vector * 1e3), h.rotation)
    };
    let grasped = hand_at(grasp.at_s).rotation;
    let mut most: f64 = 0.0;
    for (i, &t) in track.t.iter().enumerate() {
        let q = &turns[4 * i..4 * i + 4];
        let stored = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q[3], q[0], q[1], q[2],
        ));
        let h = hand_at(t);
        let want = h.rotation * grasped.inverse();
        assert!(
            stored.angle_to(&want) < 1e-5 && fuse_solid.rotation_at(t).angle_to(&want) < 1e-5,
            "at {t} s the fuse is turned {stored:?}, the hand {want:?}"
        );
        let held = h * Point3::from(grasp.fuse_in_hand_mm);
        assert!(
            dist(mm(fuse_solid.centre_at(t)), [held.x, held.y, held.z]) < 1e-3,
            "at {t} s"
        );
        most = most.max(want.angle());
    }
    // Upright until the grasp.
    assert!(fuse_solid.rotation_at(0.0).angle() < 1e-9);
    assert!(
        most > 1f64.to_radians(),
        "the hand turned only {most} rad while carrying: the test shows nothing"
    );
    println!(
        "the carried fuse turns up to {:.1} degrees",
        most.to_degrees()
    );
    // The box, and its hole, move only where it was pushed, and end where the outcome says.
    let fuse_box = solid("fuse box");
    let hole_solid = solid("hole");
    match o.box_end_mm {
        Some(b) => {
            let tr = fuse_box.track.as_ref().expect("the pushed box moves");
            let t_end = *tr.t.last().unwrap();
            let push = o
                .steps
                .iter()
                .rev()
                .find(|s| s.name.starts_with("push the box"))
                .unwrap();
            assert!((t_end - push.motion.end_s()).abs() < 1e-9);
            let p0 = mm(fuse_box.position_at(0.0));
            let p1 = mm(fuse_box.position_at(t_end));
            let s0 = scene.fuse_box.position_mm;
            assert!((p0[0] - s0[0]).hypot(p0[1] - s0[1]) < 1e-3, "{p0:?}");
            assert!(
                (p1[0] - b[0]).hypot(p1[1] - b[1]) < 1e-3,
                "{p1:?} against {b:?}"
            );
            // It never moves back, and it moves with the hole.
            let mut shift = 0.0;
            for &t in &tr.t {
                let p = mm(fuse_box.position_at(t));
                let s = (p[0] - s0[0]).hypot(p[1] - s0[1]);
                assert!(s >= shift - 1e-6, "the box went back at {t} s");
                shift = s;
                let h = mm(hole_solid.position_at(t));
                let h0 = scene.hole();
                assert!(
                    ((h[0] - h0[0]) - (p[0] - s0[0])).abs() < 1e-6
                        && ((h[1] - h0[1]) - (p[1] - s0[1])).abs() < 1e-6
                );
            }
        }
        None => assert!(fuse_box.track.is_none() && hole_solid.track.is_none()),
    }
    // The page carries the scene's solids.
    let html = v.to_html().unwrap();
    assert!(html.contains("\"track\":{") && html.contains("\"rotation\":["));
    for solid in ["table", "fuse (carried)", "hole", "fuse box"] {
        assert!(
            v.solids.iter().any(|s| s.label.starts_with(solid)),
            "{solid}"
        );
        assert!(html.contains(&format!("\"label\":\"{solid}")), "{solid}");
    }
    assert!(html.contains("bodyschema-view/1"));
}

#[test]
fn the_icub_run_replays_its_steps_and_carries_the_fuse_into_the_hole() {
    let scene = Scene::icub_cell();
    // As in tests/core/act.rs (the MLP schema, seed 3): the box lies out of the right hand's reach
    // and the left hand pushes it.
    let (_, o, v) = run(&scene, Some("icub-right_arm_torso"), 3);
    assert!(o.pushed, "{:?}", o.failure);
    assert!(o.steps.iter().any(|s| s.motion.arm.starts_with("left")));
    check(&scene, &o, &v, &[Isometry3::identity()]);
    assert_eq!(v.robots.len(), 1);
    assert!(
        v.solids
            .iter()
            .any(|s| s.label == "fuse box (pushed)" && s.track.is_some())
    );
    assert!(v.approaches.is_empty());
}

#[test]
fn the_staubli_run_marks_the_anticipated_approach_and_the_first_plan() {
    // The fuse next to a far box (as in tests/core/arm_pair.rs): pick and push together would bring
    // the arms too close, so they are re-planned one after the other.
    let mut scene = Scene::staubli_cell();
    scene.fuse.position_mm = [1050.0, 60.0];
    scene.fuse_box.position_mm = [1350.0, 60.0];
    let (cell, o, v) = run(&scene, None, 1);
    let Workcell::Pair(c) = &cell else {
        panic!("a two-arm cell")
    };
    check(&scene, &o, &v, &[c.inserter.base, c.pusher.base]);
    assert_eq!(v.robots.len(), 2);
    let base = |i: usize| {
        let b = &v.robots[i].base;
        Isometry3::from_parts(
            Translation3::new(b[0], b[1], b[2]),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                b[6], b[3], b[4], b[5],
            )),
        )
    };
    let pb = c.pusher.base.translation.vector * 1e-3;
    assert!((base(1).translation.vector - pb).norm() < 1e-6);
    let a = o.arms.clone().unwrap();
    assert_ne!(a.schedule, Schedule::Together);
    // The approaches on the page are the ones the outcome recorded.
    let kept = v
        .approaches
        .iter()
        .find(|x| x.label.contains("as scheduled"))
        .unwrap();
    assert!(
        (kept.distance - a.predicted_mm * 1e-3).abs() < 1e-12,
        "{kept:?} {a:?}"
    );
    let first = v
        .approaches
        .iter()
        .find(|x| x.label.contains("first plan"))
        .unwrap();
    assert!((first.distance - a.predicted_together_mm * 1e-3).abs() < 1e-12);
    assert!(first.distance < a.safety_mm * 1e-3 && kept.distance >= a.safety_mm * 1e-3);
    for x in [kept, first] {
        // Its points are that far apart (surfaces apart: the points face each other).
        let gap = dist(x.a, x.b);
        assert!((gap - x.distance.abs()).abs() < 1e-6, "{x:?}");
    }
    // The first plan drawn translucent, both arms, beside the executed one.
    for r in 0..2 {
        assert!(
            v.motions
                .iter()
                .any(|m| m.robot == r && m.layer == FIRST_PLAN)
        );
    }
    assert_eq!(a.first_plan.len(), 2);
}

#[test]
fn the_cli_writes_one_trials_view_and_refuses_more() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("icub.html");
    let out = Command::new(env!("CARGO_BIN_EXE_bodyschema"))
        .args(["task", "icub-fuse-box", "--view"])
        .arg(&file)
        .arg("--out")
        .arg(dir.path().join("report"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains(&format!("view: {}", file.display())),
        "{stdout}"
    );
    let html = std::fs::read_to_string(&file).unwrap();
    assert!(html.contains("fuse (carried)"));
    for extra in [
        &["--trials", "2"][..],
        &["--imagine"],
        &["--noise-curve", "1"],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_bodyschema"))
            .args(["task", "icub-fuse-box", "--view"])
            .arg(dir.path().join("no.html"))
            .args(extra)
            .arg("--out")
            .arg(dir.path().join("report2"))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && stderr.contains("--view"),
            "{extra:?}: {stderr}"
        );
        assert!(!dir.path().join("no.html").exists());
    }
}
