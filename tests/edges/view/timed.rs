//! What a page shows over time, in Chromium: closest approaches only around their moment,
//! solids that move (the carried fuse), and paths drawn as tubes a few pixels wide, dashed ones
//! in pieces.

use std::time::Duration;

use bodyschema::tasks::assembly::Workcell;
use bodyschema::tasks::scene::Scene;
use bodyschema::view::View;
use serde_json::{Value, json};

use super::cdp::Browser;
use super::{BG, H, W, far, keep};

const RED: [u8; 3] = [0xff, 0x3b, 0x30];

fn open(b: &mut Browser, page: &std::path::Path, query: &str) {
    b.open(&format!("file://{}{query}", page.display()));
    b.wait_for(
        "!!window.bodyschemaView && bodyschemaView.frames() >= 1",
        Duration::from_secs(30),
    );
}

fn at(b: &mut Browser, p: [f64; 3]) -> (f64, f64) {
    let v = b.eval(&format!("bodyschemaView.project({})", json!(p)));
    (v[0].as_f64().unwrap(), v[1].as_f64().unwrap())
}

fn no_errors(b: &mut Browser) {
    let errors: Vec<String> = serde_json::from_value(b.eval("bodyschemaView.errors")).unwrap();
    assert!(
        errors.is_empty() && b.errors.is_empty(),
        "{errors:?} {:?}",
        b.errors
    );
}

/// Pixels within `r` of `(x, y)` for which `like` holds.
fn count(
    shot: &super::cdp::Screenshot,
    (x, y): (f64, f64),
    r: i32,
    like: impl Fn([u8; 3]) -> bool,
) -> usize {
    let mut n = 0;
    for dy in -r..=r {
        for dx in -r..=r {
            if shot.at(x + dx as f64, y + dy as f64).is_some_and(&like) {
                n += 1;
            }
        }
    }
    n
}

#[test]
fn an_approach_shows_around_its_moment_and_on_request_always() {
    let dir = tempfile::tempdir().unwrap();
    let page = dir.path().join("approach.html");
    let mut v = View::new("approach");
    // A timeline of 4 s (a path well away from the approach), the approach at 2 s.
    let t: Vec<f64> = (0..=40).map(|i| i as f64 * 0.1).collect();
    let pts: Vec<[f64; 3]> = t.iter().map(|&s| [0.1 * s - 0.2, 0.4, 0.0]).collect();
    v.add_path("a path", "#5ab4ff", false, &t, &pts).unwrap();
    let (a, c) = ([-0.1, -0.2, 0.2], [0.1, -0.2, 0.2]);
    v.add_approach("approach", a, c, 0.2, 2.0).unwrap();
    v.write_html(&page).unwrap();

    let mut b = Browser::start(W, H);
    open(&mut b, &page, "?t=2");
    for id in ["show-grid", "show-paths"] {
        b.eval(&format!("document.getElementById('{id}').click()"));
    }
    let red = |c: [u8; 3]| far(c, RED) < 40;
    let mid = [0.0, -0.2, 0.2];
    let check = |b: &mut Browser, t: f64, drawn: bool, what: &str| {
        b.eval(&format!("bodyschemaView.setTime({t})"));
        b.pump(Duration::from_millis(100));
        let shot = b.screenshot();
        keep(&shot, &format!("approach-{what}.png"));
        let state = b.eval("bodyschemaView.approaches()[0]");
        assert_eq!(state["visible"], json!(drawn), "{what}: {state}");
        for p in [a, c, mid] {
            let xy = at(b, p);
            let n = count(&shot, xy, 2, red);
            assert_eq!(
                n > 0,
                drawn,
                "{what}: {n} red pixels at {p:?} ({xy:?}) at {t} s"
            );
        }
    };
    check(&mut b, 2.0, true, "at-its-moment");
    check(&mut b, 2.2, true, "just-after");
    check(&mut b, 0.5, false, "long-before");
    check(&mut b, 3.6, false, "long-after");
    // Fading out between 0.25 s and 0.5 s from it.
    b.eval("bodyschemaView.setTime(2.4)");
    let w = b
        .eval("bodyschemaView.approaches()[0].weight")
        .as_f64()
        .unwrap();
    assert!(w > 0.0 && w < 1.0, "weight {w} at 0.4 s from it");
    // The switch shows every approach at every time.
    b.eval("document.getElementById('show-approaches-always').click()");
    check(&mut b, 0.5, true, "always");
    no_errors(&mut b);

    // Without a timeline it always shows.
    let still = dir.path().join("still.html");
    let mut v = View::new("still");
    v.add_approach("approach", a, c, 0.2, 2.0).unwrap();
    v.write_html(&still).unwrap();
    open(&mut b, &still, "");
    assert_eq!(
        b.eval("bodyschemaView.approaches()[0].visible"),
        json!(true)
    );
    let shot = b.screenshot();
    let xy = at(&mut b, mid);
    assert!(count(&shot, xy, 2, red) > 0);
    no_errors(&mut b);
}

#[test]
fn paths_are_tubes_a_few_pixels_wide_and_dashed_ones_in_pieces() {
    let dir = tempfile::tempdir().unwrap();
    let page = dir.path().join("paths.html");
    let mut v = View::new("paths");
    let t: Vec<f64> = (0..=100).map(|i| i as f64 * 0.01).collect();
    let solid: Vec<[f64; 3]> = t.iter().map(|&s| [0.6 * s - 0.3, 0.1, 0.1]).collect();
    let dashed: Vec<[f64; 3]> = t.iter().map(|&s| [0.6 * s - 0.3, -0.1, 0.1]).collect();
    v.add_path("solid", "#39d353", false, &t, &solid).unwrap();
    v.add_path("dashed", "#ff9f1c", true, &t, &dashed).unwrap();
    v.write_html(&page).unwrap();
    let mut b = Browser::start(W, H);
    open(&mut b, &page, "?t=1");
    b.eval("document.getElementById('show-grid').click()");
    b.pump(Duration::from_millis(200));
    let shot = b.screenshot();
    keep(&shot, "paths.png");
    let green = |c: [u8; 3]| far(c, [0x39, 0xd3, 0x53]) < 50;
    let orange = |c: [u8; 3]| far(c, [0xff, 0x9f, 0x1c]) < 50;
    // Across the solid path, at a few places: at least 2 pixels wide (a line is 1).
    let mut widths = Vec::new();
    for f in [0.25, 0.4, 0.6] {
        let p0 = at(&mut b, [0.6 * f - 0.3, 0.1, 0.1]);
        let p1 = at(&mut b, [0.6 * (f + 0.01) - 0.3, 0.1, 0.1]);
        let (dx, dy) = (p1.0 - p0.0, p1.1 - p0.1);
        let l = dx.hypot(dy);
        let (nx, ny) = (-dy / l, dx / l);
        let w = (-20..=20)
            .filter(|&k| {
                shot.at(p0.0 + nx * k as f64 * 0.5, p0.1 + ny * k as f64 * 0.5)
                    .is_some_and(green)
            })
            .count() as f64
            * 0.5;
        widths.push(w);
    }
    assert!(
        widths.iter().all(|&w| (2.0..=12.0).contains(&w)),
        "the solid path is {widths:?} px wide"
    );
    // Along the dashed one: dashes and gaps.
    let (mut on, mut off) = (0, 0);
    for i in 10..=90 {
        let f = i as f64 / 100.0;
        let xy = at(&mut b, [0.6 * f - 0.3, -0.1, 0.1]);
        if count(&shot, xy, 1, orange) > 0 {
            on += 1;
        } else if count(&shot, xy, 1, |c| far(c, BG) < 12) > 0 {
            off += 1;
        }
    }
    assert!(
        on > 15 && off > 10,
        "dashed: {on} points on a dash, {off} in a gap"
    );
    // Half way, the bright part ends half way: the far half is only the faint whole.
    b.eval("bodyschemaView.setTime(0.5)");
    b.pump(Duration::from_millis(100));
    let half = b.screenshot();
    let near = at(&mut b, [0.6 * 0.25 - 0.3, 0.1, 0.1]);
    let far_end = at(&mut b, [0.6 * 0.8 - 0.3, 0.1, 0.1]);
    assert!(count(&half, near, 1, green) > 0);
    assert_eq!(
        count(&half, far_end, 1, green),
        0,
        "the part not yet travelled is bright"
    );
    assert!(
        count(&half, far_end, 1, |c| far(c, BG) > 12) > 0,
        "the faint whole is not drawn"
    );
    println!("path widths {widths:?} px; dashed {on} on, {off} off");
    no_errors(&mut b);
}

#[test]
fn the_carried_fuse_moves_with_the_hand_on_the_task_page() {
    let scene = Scene::icub_cell();
    let schema = bodyschema::schema::shipped::load("icub-right_arm_torso").unwrap();
    let cell = Workcell::for_scene(&scene, Some(&schema)).unwrap();
    let o = cell.run(&scene, 3, &cell.params()).unwrap();
    let v = bodyschema::view::assembly::view(&scene, &cell, &o, "test").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let page = dir.path().join("task.html");
    v.write_html(&page).unwrap();
    let fuse = v
        .solids
        .iter()
        .position(|s| s.label == "fuse (carried)")
        .unwrap();
    let carry = o
        .steps
        .iter()
        .find(|s| s.name.starts_with("carry"))
        .unwrap()
        .motion
        .end_s();

    let mut b = Browser::start(W, H);
    open(&mut b, &page, "?t=0");
    for id in ["show-frames", "show-grid", "show-paths", "show-goals"] {
        b.eval(&format!("document.getElementById('{id}').click()"));
    }
    // The fuse's red where the library puts its centre, then and later.
    let fuse_red = |c: [u8; 3]| {
        let [r, g, bl] = c.map(i32::from);
        r > 110 && r > 2 * g && r > 2 * bl
    };
    let centre = |t: f64| v.solids[fuse].centre_at(t);
    let (radius, half) = match v.solids[fuse].solid {
        bodyschema::view::Solid::Cylinder { radius, height, .. } => (radius, 0.5 * height),
        _ => unreachable!(),
    };
    let box_of = |b: &mut Browser| -> Value { b.eval(&format!("bodyschemaView.solids()[{fuse}]")) };
    let mut seen = Vec::new();
    for (t, what) in [(0.0, "start"), (carry, "carried")] {
        b.eval(&format!("bodyschemaView.setTime({t})"));
        b.pump(Duration::from_millis(150));
        let shot = b.screenshot();
        keep(&shot, &format!("task-fuse-{what}.png"));
        // three.js's fuse is where the library says, turned as it says: the drawn turn is the
        // library's, and the world box of its vertices is a cylinder's along that turn's axis
        // (half extent |u_k| h + r sqrt(1 - u_k^2); the 28-gon is within 0.1 mm of the circle).
        let bx = box_of(&mut b);
        let c = centre(t);
        let turn = v.solids[fuse].rotation_at(t);
        let drawn: Vec<f64> = serde_json::from_value(bx["rotation"].clone()).unwrap();
        let drawn = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            drawn[3], drawn[0], drawn[1], drawn[2],
        ));
        assert!(
            drawn.angle_to(&turn) < 1e-4,
            "{what}: drawn turned {drawn:?}, the library says {turn:?}"
        );
        let u = turn * nalgebra::Vector3::z();
        for k in 0..3 {
            let (lo, hi) = (
                bx["min"][k].as_f64().unwrap(),
                bx["max"][k].as_f64().unwrap(),
            );
            let mid = 0.5 * (lo + hi);
            assert!(
                (mid - c[k]).abs() < 1e-5,
                "{what}: fuse box {bx} against {c:?}"
            );
            let want = u[k].abs() * half + radius * (1.0 - u[k] * u[k]).max(0.0).sqrt();
            assert!(
                (0.5 * (hi - lo) - want).abs() < 1e-4,
                "{what}: the fuse's half extent along {k} is {}, turned by {turn:?} it is {want}",
                0.5 * (hi - lo)
            );
        }
        println!(
            "{what}: the fuse turned {:.1} degrees from upright",
            turn.angle().to_degrees()
        );
        seen.push((shot, at(&mut b, c)));
    }
    let moved = (seen[1].1.0 - seen[0].1.0).hypot(seen[1].1.1 - seen[0].1.1);
    assert!(moved > 20.0, "the fuse moved {moved} px on the screen");
    for (k, (shot, xy)) in seen.iter().enumerate() {
        let n = count(shot, *xy, 3, fuse_red);
        assert!(n >= 5, "{k}: {n} fuse pixels where the fuse is");
    }
    // Where it stood, after it was carried off, there is no fuse left.
    let left = count(&seen[1].0, seen[0].1, 3, fuse_red);
    assert!(left <= 2, "{left} fuse pixels where the fuse was");
    // Played, it moves.
    b.eval(&format!(
        "bodyschemaView.setTime({})",
        o.grasp.as_ref().unwrap().at_s
    ));
    let before = box_of(&mut b);
    b.eval("document.getElementById('speed').value = '2'; document.getElementById('speed').dispatchEvent(new Event('change'))");
    b.eval("document.getElementById('play').click()");
    b.pump(Duration::from_millis(1500));
    let after = box_of(&mut b);
    let d: f64 = (0..3)
        .map(|k| (after["min"][k].as_f64().unwrap() - before["min"][k].as_f64().unwrap()).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(d > 0.01, "the fuse moved {d} m while playing");
    no_errors(&mut b);
}

/// How many pixels across the line from `a` to `b` (world) is at `f` of the way, counting
/// those for which `like` holds on a scan across it in half-pixel steps.
fn width_across(
    b: &mut Browser,
    shot: &super::cdp::Screenshot,
    a: [f64; 3],
    c: [f64; 3],
    f: f64,
    like: impl Fn([u8; 3]) -> bool,
) -> f64 {
    let lerp = |g: f64| std::array::from_fn(|k| a[k] + g * (c[k] - a[k]));
    let p0 = at(b, lerp(f));
    let p1 = at(b, lerp(f + 0.01));
    let (dx, dy) = (p1.0 - p0.0, p1.1 - p0.1);
    let l = dx.hypot(dy);
    let (nx, ny) = (-dy / l, dx / l);
    (-20..=20)
        .filter(|&k| {
            shot.at(p0.0 + nx * k as f64 * 0.5, p0.1 + ny * k as f64 * 0.5)
                .is_some_and(&like)
        })
        .count() as f64
        * 0.5
}

#[test]
fn approach_lines_goal_axes_and_volume_edges_are_as_wide_as_the_paths() {
    let dir = tempfile::tempdir().unwrap();
    let page = dir.path().join("lines.html");
    let mut v = View::new("lines");
    let (a, c) = ([0.1, -0.25, 0.2], [0.35, -0.25, 0.2]);
    v.add_approach("approach", a, c, 0.25, 0.0).unwrap();
    let goal = [0.15, 0.25, 0.05];
    v.add_goal("goal", goal, Some([0.0, 0.0, 1.0]));
    let (lo, hi) = ([-0.35, 0.05, 0.0], [-0.1, 0.3, 0.2]);
    v.add_volume("volume", lo, hi).unwrap();
    v.write_html(&page).unwrap();
    let mut b = Browser::start(W, H);
    open(&mut b, &page, "");
    b.eval("document.getElementById('show-grid').click()");
    b.pump(Duration::from_millis(200));
    let shot = b.screenshot();
    keep(&shot, "lines.png");
    let red = |c: [u8; 3]| far(c, RED) < 50;
    let pink = |c: [u8; 3]| far(c, [0xff, 0x4d, 0x6d]) < 50;
    let teal = |c: [u8; 3]| far(c, [0x59, 0xc3, 0xc3]) < 50;
    // The goal's axis: its tip, as the page draws it (8 markers long), past the goal's ball.
    let size = b
        .eval("(() => { const c = JSON.parse(document.getElementById('scene').textContent).camera; return Math.hypot(c.eye[0] - c.target[0], c.eye[1] - c.target[1], c.eye[2] - c.target[2]); })()")
        .as_f64()
        .unwrap();
    let marker = (0.008 * size).max(0.004);
    let tip = [goal[0], goal[1], goal[2] + 8.0 * marker];
    let mut widths = Vec::new();
    for (what, p, q, f, like) in [
        ("approach", a, c, 0.5, &red as &dyn Fn([u8; 3]) -> bool),
        ("approach", a, c, 0.3, &red),
        ("goal axis", goal, tip, 0.6, &pink),
        ("goal axis", goal, tip, 0.8, &pink),
        // A top edge along x, and a vertical one, away from the corners.
        (
            "volume edge",
            [lo[0], lo[1], hi[2]],
            [hi[0], lo[1], hi[2]],
            0.5,
            &teal,
        ),
        (
            "volume edge",
            [hi[0], lo[1], lo[2]],
            [hi[0], lo[1], hi[2]],
            0.5,
            &teal,
        ),
    ] {
        let w = width_across(&mut b, &shot, p, q, f, like);
        // A WebGL line is 1 pixel; the paths' tubes 2.5-3.5.
        assert!((2.0..=5.0).contains(&w), "the {what} is {w} px wide");
        widths.push((what, w));
    }
    println!("line widths {widths:?} px");
    no_errors(&mut b);
}

/// Runs `bodyschema task SCENE --view` (its report into a temporary folder) and returns the
/// page and its scene.
fn task_page(dir: &std::path::Path, scene: &str) -> (std::path::PathBuf, Value) {
    let page = dir.join(format!("{scene}.html"));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_bodyschema"))
        .args(["task", scene, "--view"])
        .arg(&page)
        .arg("--out")
        .arg(dir.join(format!("{scene}-report")))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let data = scene_of(&page);
    (page, data)
}

/// The scene a page embeds.
fn scene_of(page: &std::path::Path) -> Value {
    let html = std::fs::read_to_string(page).unwrap();
    let json = html.split("id=\"scene\">").nth(1).unwrap();
    serde_json::from_str(&json[..json.find("</script>").unwrap()]).unwrap()
}

/// The task pages `bodyschema task --view` writes, everything shown, at a moment that shows the
/// carried fuse turned in the hand (the iCub) and the anticipated approach (the two arms): no
/// errors, the fuse drawn turned, the approach drawn. `BODYSCHEMA_VIEW_SHOTS` keeps them as the
/// docs' figures (docs/img/view-icub-task.png, view-staubli-replan.png), at 1000 x 640.
#[test]
fn the_task_pages_show_the_turned_fuse_and_the_approach() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = Browser::start(1000, 640);
    // The two arms re-planned, as in task_view.rs: the fuse next to a far box.
    let mut cell_scene = Scene::staubli_cell();
    cell_scene.fuse.position_mm = [1050.0, 60.0];
    cell_scene.fuse_box.position_mm = [1350.0, 60.0];
    let cell = Workcell::for_scene(&cell_scene, None).unwrap();
    let o = cell.run(&cell_scene, 1, &cell.params()).unwrap();
    assert!(
        !o.arms.as_ref().unwrap().first_plan.is_empty(),
        "not re-planned"
    );
    let replan = dir.path().join("replan.html");
    bodyschema::view::assembly::view(&cell_scene, &cell, &o, "two TX90L arms, re-planned")
        .unwrap()
        .write_html(&replan)
        .unwrap();
    for (scene, shot_name, wanted) in [
        ("icub-fuse-box", "view-icub-task.png", "as scheduled"),
        (
            "staubli re-planned",
            "view-staubli-replan.png",
            "first plan",
        ),
    ] {
        let (page, data) = if scene == "icub-fuse-box" {
            task_page(dir.path(), scene)
        } else {
            (replan.clone(), scene_of(&replan))
        };
        let solids = data["solids"].as_array().unwrap();
        let fuse = solids
            .iter()
            .position(|s| s["label"] == "fuse (carried)")
            .unwrap();
        let track = &solids[fuse]["track"];
        let ts: Vec<f64> = serde_json::from_value(track["t"].clone()).unwrap();
        let approaches = data["approaches"].as_array().unwrap();
        // The two arms at the first plan's anticipated approach; the iCub half way through the
        // carry (2 s from the grasp).
        let mark = approaches
            .iter()
            .find(|a| a["label"].as_str().unwrap().contains(wanted));
        let t = match mark {
            Some(a) => a["t"].as_f64().unwrap(),
            None => (ts[0] + 1.0).min(ts[ts.len() - 1]),
        };
        open(&mut b, &page, &format!("?t={t}"));
        b.pump(Duration::from_millis(300));
        let shot = b.screenshot();
        keep(&shot, shot_name);
        let drawn = b.eval(&format!("bodyschemaView.solids()[{fuse}].rotation"));
        let turn: Vec<f64> = serde_json::from_value(drawn).unwrap();
        let angle = 2.0 * turn[3].abs().min(1.0).acos();
        let shown: Vec<Value> =
            serde_json::from_value(b.eval("bodyschemaView.approaches()")).unwrap();
        println!(
            "{scene} at {t:.2} s: the fuse turned {:.1} degrees; approaches shown {:?}",
            angle.to_degrees(),
            shown
                .iter()
                .map(|a| a["weight"].as_f64().unwrap())
                .collect::<Vec<_>>()
        );
        if approaches.is_empty() {
            assert!(angle > 1f64.to_radians(), "{scene}: the fuse is not turned");
        } else {
            assert!(
                shown.iter().any(|a| a["weight"].as_f64() == Some(1.0)),
                "{shown:?}"
            );
            let a = mark.unwrap();
            let mid: Vec<f64> = (0..3)
                .map(|k| 0.5 * (a["a"][k].as_f64().unwrap() + a["b"][k].as_f64().unwrap()))
                .collect();
            let xy = at(&mut b, [mid[0], mid[1], mid[2]]);
            assert!(
                count(&shot, xy, 2, |c| far(c, RED) < 40) > 0,
                "{scene}: no approach drawn at {xy:?}"
            );
        }
        no_errors(&mut b);
    }
}
