//! The 3D view in a real browser: headless Chromium (SwiftShader WebGL) opens the pages
//! `bodyschema reach --view` and `bodyschema view` write, and the test checks what they draw
//! against the library's own kinematics: no console errors, a canvas that is not blank, the
//! robot's pixels where the projection of its links says, and an animation that advances.
//!
//! Figures (page size, load time, frames per second): `cargo test --release --test edges view:: --
//! --nocapture`. `BODYSCHEMA_VIEW_SHOTS=DIR` keeps the screenshots.

mod cdp;
mod input;
mod meshes;
mod timed;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use bodyschema::io::trajectory::TrajectoryFile;
use bodyschema::kinematics::builtin;
use bodyschema::view::{Camera, View, link_segments};
use cdp::{Browser, Screenshot};
use serde_json::json;

const W: u32 = 1000;
const H: u32 = 700;
const BG: [u8; 3] = [0x1d, 0x21, 0x29];

fn bodyschema(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_bodyschema"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "bodyschema {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Where the page's camera puts a world point, in CSS pixels of a `w` x `h` canvas: the test's
/// own perspective projection, independent of three.js.
fn project(c: &Camera, w: f64, h: f64, p: [f64; 3]) -> Option<(f64, f64, f64)> {
    use nalgebra::{Point3, Vector3};
    let view = nalgebra::Isometry3::look_at_rh(
        &Point3::from(c.eye),
        &Point3::from(c.target),
        &Vector3::from(c.up),
    );
    let q = view * Point3::from(p);
    if q.z >= -1e-6 {
        return None;
    }
    let f = 1.0 / (0.5 * c.fov_deg.to_radians()).tan();
    let (xn, yn) = (f * h / w * q.x / -q.z, f * q.y / -q.z);
    Some(((xn + 1.0) / 2.0 * w, (1.0 - yn) / 2.0 * h, -q.z))
}

/// The `p`-th percentile of sorted values (nearest rank).
#[cfg(feature = "service")]
fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((p / 100.0) * (sorted.len() - 1) as f64).round() as usize]
}

fn far(a: [u8; 3], b: [u8; 3]) -> u32 {
    (0..3)
        .map(|k| (a[k] as i32 - b[k] as i32).unsigned_abs())
        .max()
        .unwrap()
}

/// The sample of `file` nearest `t` and its full posture.
fn posture_at(model: &bodyschema::kinematics::Model, file: &TrajectoryFile, k: usize) -> Vec<f64> {
    let mut q = model.home();
    for (name, v) in file.joints.iter().zip(&file.samples[k].q_rad) {
        q[model.joint_index(name).unwrap()] = *v;
    }
    q
}

fn keep(shot: &Screenshot, name: &str) {
    if let Some(dir) = std::env::var_os("BODYSCHEMA_VIEW_SHOTS") {
        std::fs::create_dir_all(&dir).unwrap();
        shot.save(&Path::new(&dir).join(name));
    }
}

/// Asserts that the canvas shows the background at a grid of points more than `r + 14` pixels
/// from every `(x, y, r)` of `near` (over 300 of them on the canvas, at most 0.5 % astray).
fn assert_background_away(
    b: &mut Browser,
    shot: &Screenshot,
    near: &[(f64, f64, f64)],
    what: &str,
) {
    let mut away = Vec::new();
    for gy in (10..H - 50).step_by(23) {
        for gx in (10..W - 10).step_by(23) {
            let (x, y) = (gx as f64, gy as f64);
            if near
                .iter()
                .all(|(px, py, r)| (x - px).hypot(y - py) > r + 14.0)
            {
                away.push((x, y));
            }
        }
    }
    let away = on_canvas(b, &away);
    assert!(away.len() > 300, "{} background points", away.len());
    let stray = away
        .iter()
        .filter(|(x, y)| shot.at(*x, *y).is_some_and(|c| far(c, BG) > 12))
        .count();
    assert!(
        stray as f64 <= 0.005 * away.len() as f64,
        "{stray} of {} points away from {what} are not background",
        away.len()
    );
}

/// The points where the canvas itself is (no legend or control bar over it).
fn on_canvas(b: &mut Browser, pts: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let js = format!(
        "{}.map(([x, y]) => {{ const e = document.elementFromPoint(x, y); return !!e && e.id === 'view'; }})",
        json!(pts.iter().map(|p| [p.0, p.1]).collect::<Vec<_>>())
    );
    let visible = b.eval(&js);
    pts.iter()
        .zip(visible.as_array().unwrap())
        .filter(|(_, v)| v.as_bool().unwrap())
        .map(|(p, _)| *p)
        .collect()
}

/// three.js's scene graph places robot 0's links where the library's kinematics does.
fn assert_drawn_at(
    b: &mut Browser,
    robot: &bodyschema::view::RobotView,
    posture: &[f64],
    what: &str,
) {
    let drawn = b.eval("bodyschemaView.linkSegments(0)");
    let want = link_segments(robot, posture);
    let drawn = drawn.as_array().unwrap();
    assert_eq!(drawn.len(), want.len(), "{what}");
    for (d, (a, e)) in drawn.iter().zip(&want) {
        for (end, w) in [(&d[0], a), (&d[1], e)] {
            for k in 0..3 {
                let got = end[k].as_f64().unwrap();
                assert!(
                    (got - w[k]).abs() < 1e-5,
                    "{what}: link end {end} against {w:?}"
                );
            }
        }
    }
}

#[test]
fn a_reach_page_draws_the_robot_where_its_links_are_and_plays() {
    let dir = tempfile::tempdir().unwrap();
    let traj = dir.path().join("reach.json");
    let page = dir.path().join("reach.html");
    let reach_page = dir.path().join("reach-direct.html");
    let (t, p, r) = (
        traj.to_str().unwrap(),
        page.to_str().unwrap(),
        reach_page.to_str().unwrap(),
    );
    bodyschema(&[
        "reach",
        "--exact",
        "--target=-300,100,50",
        "--trajectory",
        t,
        "--view",
        r,
    ]);
    bodyschema(&["view", t, "-o", p]);
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(html.contains("three.js 0.187.0") && !html.contains("src=\"http"));

    // What the library says the page shows.
    let file = TrajectoryFile::read(&traj).unwrap();
    let model = builtin::load("icub").unwrap();
    let view: View = bodyschema::view::reach::view(&model, &file, "x").unwrap();
    let camera = view.camera();
    let k = file.samples.len() / 2;
    let posture = posture_at(&model, &file, k);
    let segments = link_segments(&view.robots[0], &posture);
    assert!(segments.len() >= 12, "{} links", segments.len());

    let mut b = Browser::start(W, H);
    let t0 = Instant::now();
    b.open(&format!(
        "file://{}?t={}",
        page.display(),
        file.samples[k].t
    ));
    b.wait_for(
        "!!window.bodyschemaView && bodyschemaView.frames() >= 1",
        Duration::from_secs(30),
    );
    let opened_ms = t0.elapsed().as_secs_f64() * 1e3;
    let load_ms = b.eval("bodyschemaView.loadMs").as_f64().unwrap();
    let size = b.eval("[innerWidth, innerHeight]");
    let (w, h) = (size[0].as_f64().unwrap(), size[1].as_f64().unwrap());
    assert_eq!((w, h), (W as f64, H as f64));

    assert_drawn_at(&mut b, &view.robots[0], &posture, "mid-reach");

    // The links alone: frames, grid, paths and goals switched off.
    for id in ["show-frames", "show-grid", "show-paths", "show-goals"] {
        b.eval(&format!("document.getElementById('{id}').click()"));
    }
    b.pump(Duration::from_millis(300));
    let shot = b.screenshot();
    keep(&shot, "reach-links.png");
    let not_bg = shot.rgb.iter().filter(|c| far(**c, BG) > 12).count();
    assert!(
        not_bg as f64 > 0.02 * shot.rgb.len() as f64,
        "the canvas is nearly blank: {not_bg} pixels drawn"
    );

    // Every link's pixels are the robot's, and away from the links there is only background.
    let radius = view.robots[0].link_radius;
    let mut along = Vec::new();
    let mut reach_px = Vec::new(); // (x, y, radius on screen) of points along the links
    for (a, e) in &segments {
        for i in 0..=20 {
            let f = i as f64 / 20.0;
            let p = [
                a[0] + f * (e[0] - a[0]),
                a[1] + f * (e[1] - a[1]),
                a[2] + f * (e[2] - a[2]),
            ];
            let (x, y, depth) = project(&camera, w, h, p).unwrap();
            let px_per_m = h / 2.0 / (0.5 * camera.fov_deg.to_radians()).tan() / depth;
            reach_px.push((x, y, radius * px_per_m));
            if (1..20).contains(&i) && i % 4 == 0 {
                along.push((x, y));
            }
        }
    }
    let checked = on_canvas(&mut b, &along);
    assert!(
        checked.len() >= 30,
        "only {} link points on the canvas",
        checked.len()
    );
    let robot_like = checked
        .iter()
        .filter(|(x, y)| shot.at(*x, *y).is_some_and(|c| far(c, BG) > 30))
        .count();
    let missed: Vec<_> = checked
        .iter()
        .filter(|(x, y)| shot.at(*x, *y).is_none_or(|c| far(c, BG) <= 30))
        .map(|(x, y)| (x.round(), y.round(), shot.at(*x, *y)))
        .collect();
    assert!(
        robot_like as f64 >= 0.95 * checked.len() as f64,
        "{robot_like} of {} points along the links show the robot; missed {missed:?}",
        checked.len()
    );
    let near: Vec<(f64, f64, f64)> = reach_px.iter().map(|&(x, y, r)| (x, y, 1.6 * r)).collect();
    assert_background_away(&mut b, &shot, &near, "every link");

    // Played, time advances and the hand moves.
    b.eval("document.getElementById('show-paths').click()");
    let hand_before = b.eval("bodyschemaView.linkSegments(0).at(-1)[1]");
    let time_before = b.eval("bodyschemaView.time()").as_f64().unwrap();
    b.eval("document.getElementById('speed').value = '0.1'; document.getElementById('speed').dispatchEvent(new Event('change'))");
    b.eval("document.getElementById('play').click()");
    let frames0 = b.eval("bodyschemaView.frames()").as_f64().unwrap();
    let t_play = Instant::now();
    b.pump(Duration::from_secs(2));
    let frames1 = b.eval("bodyschemaView.frames()").as_f64().unwrap();
    let fps = (frames1 - frames0) / t_play.elapsed().as_secs_f64();
    let time_after = b.eval("bodyschemaView.time()").as_f64().unwrap();
    let hand_after = b.eval("bodyschemaView.linkSegments(0).at(-1)[1]");
    assert!(b.eval("bodyschemaView.playing()") == json!(true));
    assert!(
        time_after > time_before + 0.05,
        "time {time_before} -> {time_after} while playing"
    );
    let moved: f64 = (0..3)
        .map(|k| (hand_after[k].as_f64().unwrap() - hand_before[k].as_f64().unwrap()).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(moved > 1e-3, "the hand moved {moved} m while playing");
    let played = b.screenshot();
    keep(&played, "reach-playing.png");
    let changed = played
        .rgb
        .iter()
        .zip(&shot.rgb)
        .filter(|(a, c)| far(**a, **c) > 12)
        .count();
    assert!(changed > 500, "{changed} pixels changed while playing");

    let errors: Vec<String> = serde_json::from_value(b.eval("bodyschemaView.errors")).unwrap();
    assert!(
        errors.is_empty() && b.errors.is_empty(),
        "{errors:?} {:?}",
        b.errors
    );
    println!(
        "reach page: {} bytes; load (navigation to first frame) {load_ms:.0} ms, opened and \
         drawing {opened_ms:.0} ms after the command; {fps:.1} frames/s playing \
         (headless Chromium, SwiftShader, {W}x{H})",
        html.len()
    );
}

#[test]
fn a_seventeen_dof_page_with_a_thousand_samples_loads_and_draws() {
    let dir = tempfile::tempdir().unwrap();
    let page = dir.path().join("both.html");
    let traj = dir.path().join("both.json");
    bodyschema(&[
        "reach",
        "--exact",
        "--arm",
        "both",
        "--target=-280,120,60",
        "--target-left=-280,-120,60",
        "--trajectory-steps",
        "1000",
        "--trajectory",
        traj.to_str().unwrap(),
        "--view",
        page.to_str().unwrap(),
    ]);
    let file = TrajectoryFile::read(&traj).unwrap();
    assert_eq!(file.joints.len(), 17);
    assert!(file.samples.len() >= 1000, "{} samples", file.samples.len());
    let bytes = std::fs::metadata(&page).unwrap().len();

    let mut b = Browser::start(W, H);
    b.open(&format!("file://{}", page.display()));
    b.wait_for(
        "!!window.bodyschemaView && bodyschemaView.frames() >= 1",
        Duration::from_secs(30),
    );
    let load_ms = b.eval("bodyschemaView.loadMs").as_f64().unwrap();
    assert!(
        b.eval("bodyschemaView.time()").as_f64().unwrap() > 0.0,
        "the page plays on opening"
    );
    b.eval("bodyschemaView.setTime(0)");
    b.eval("document.getElementById('speed').value = '0.1'; document.getElementById('speed').dispatchEvent(new Event('change'))");
    b.eval("document.getElementById('play').click()");
    let f0 = b.eval("bodyschemaView.frames()").as_f64().unwrap();
    let t = Instant::now();
    b.pump(Duration::from_secs(2));
    let fps =
        (b.eval("bodyschemaView.frames()").as_f64().unwrap() - f0) / t.elapsed().as_secs_f64();
    assert_eq!(b.eval("bodyschemaView.playing()"), json!(true));
    let shot = b.screenshot();
    keep(&shot, "both-arms.png");
    let drawn = shot.rgb.iter().filter(|c| far(**c, BG) > 12).count();
    assert!(
        drawn as f64 > 0.02 * shot.rgb.len() as f64,
        "{drawn} pixels drawn"
    );
    let errors: Vec<String> = serde_json::from_value(b.eval("bodyschemaView.errors")).unwrap();
    assert!(
        errors.is_empty() && b.errors.is_empty(),
        "{errors:?} {:?}",
        b.errors
    );
    println!(
        "17-DoF iCub, {} samples: page {bytes} bytes ({:.0} KB of it three.js); load {load_ms:.0} \
         ms; {fps:.1} frames/s playing",
        file.samples.len(),
        652.0
    );
}

#[test]
fn a_world_page_loads_and_draws_the_true_body_over_the_others() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w");
    bodyschema(&[
        "world",
        "examples/worlds/ur5.toml",
        "--engine",
        "kinematic",
        "--looks",
        "60",
        "--check-looks",
        "10",
        "--goals",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    let page = out.join("world.html");
    let bytes = std::fs::metadata(&page).unwrap().len();
    let html = std::fs::read_to_string(&page).unwrap();
    let json = html.split("id=\"scene\">").nth(1).unwrap();
    let scene: serde_json::Value =
        serde_json::from_str(&json[..json.find("</script>").unwrap()]).unwrap();
    let sk = &scene["skeletons"][0];
    let n = sk["n_points"].as_u64().unwrap() as usize;
    let pts: Vec<f64> = serde_json::from_value(sk["points"].clone()).unwrap();
    let end = &pts[pts.len() - 3 * n..];

    let mut b = Browser::start(W, H);
    b.open(&format!("file://{}", page.display()));
    b.wait_for(
        "!!window.bodyschemaView && bodyschemaView.frames() >= 1",
        Duration::from_secs(30),
    );
    let load_ms = b.eval("bodyschemaView.loadMs").as_f64().unwrap();
    let (t0, t1) = {
        let r = b.eval("bodyschemaView.range()");
        (r[0].as_f64().unwrap(), r[1].as_f64().unwrap())
    };
    let want_end = sk["t"]
        .as_array()
        .unwrap()
        .last()
        .unwrap()
        .as_f64()
        .unwrap();
    assert!(
        t0 == 0.0 && (t1 - want_end).abs() < 1e-9,
        "timeline {t0}..{t1}"
    );
    // At the end, three.js draws the true body's points where the world's referee put them.
    b.eval(&format!("bodyschemaView.setTime({t1})"));
    let drawn = b.eval("bodyschemaView.skeletons()");
    let drawn = drawn[0]["points"].as_array().unwrap();
    assert_eq!(drawn.len(), n);
    for (k, p) in drawn.iter().enumerate() {
        for c in 0..3 {
            let got = p[c].as_f64().unwrap();
            assert!((got - end[3 * k + c]).abs() < 1e-9, "point {k}: {p}");
        }
    }
    // The true hand is drawn in its colour over the description's and the learnt robots.
    let hand = &end[18..21];
    let at = b.eval(&format!("bodyschemaView.project({})", json!(hand)));
    let (x, y) = (at[0].as_f64().unwrap(), at[1].as_f64().unwrap());
    let shot = b.screenshot();
    keep(&shot, "world.png");
    let green = [0x3d, 0xdc, 0x84];
    let c = shot.at(x, y).expect("the hand is on the canvas");
    assert!(
        far(c, green) <= 40,
        "{c:?} at the true hand ({x:.0}, {y:.0})"
    );
    let drawn = shot.rgb.iter().filter(|c| far(**c, BG) > 12).count();
    assert!(
        drawn as f64 > 0.01 * shot.rgb.len() as f64,
        "{drawn} pixels drawn"
    );
    let errors: Vec<String> = serde_json::from_value(b.eval("bodyschemaView.errors")).unwrap();
    assert!(
        errors.is_empty() && b.errors.is_empty(),
        "{errors:?} {:?}",
        b.errors
    );
    println!(
        "world page (UR5, kinematic, 3 goals, {} samples): {bytes} bytes; load {load_ms:.0} ms",
        sk["t"].as_array().unwrap().len()
    );
}

/// The full posture of `model` with the service's joints `names` at `q` (others at home).
#[cfg(feature = "service")]
fn full_posture(model: &bodyschema::kinematics::Model, names: &[String], q: &[f64]) -> Vec<f64> {
    let mut p = model.home();
    for (n, v) in names.iter().zip(q) {
        p[model.joint_index(n).unwrap()] = *v;
    }
    p
}

#[cfg(feature = "service")]
#[test]
fn the_live_page_moves_with_the_services_stream() {
    use bodyschema::body::{Arms, Body, Knowledge};
    use bodyschema::service::Engine;
    use bodyschema::service::bench::query;
    use bodyschema::service::server::{Service, ServiceConfig, zenoh_config};
    use bodyschema::service::web::{WebServer, live_page};
    use zenoh::Wait;

    let model = builtin::load("icub").unwrap();
    let engine = Engine::new(
        Body::of_model(&model)
            .arms(Arms::Both, true)
            .knowledge(&Knowledge::Exact),
    )
    .unwrap();
    let ep = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port())
    };
    let mut cfg =
        ServiceConfig::new(zenoh_config(None, std::slice::from_ref(&ep), &[], false).unwrap());
    cfg.trajectory_rate_hz = 100.0;
    let service = Service::start(engine, cfg).unwrap();
    let prefix = service.prefix().to_string();
    let page = live_page(&model, None, &service).unwrap();
    let web = WebServer::start("127.0.0.1:0", page, service.tap()).unwrap();
    let names = service.engine().joints().to_vec();
    let start = service.engine().current();

    // What the library draws for the service's robot.
    let mut v = View::new("x");
    let robot = v
        .add_robot(&model, nalgebra::Isometry3::identity(), &[])
        .unwrap();
    let robot = v.robots[robot.0].clone();

    let mut b = Browser::start(W, H);
    b.open(&format!("http://{}/", web.local_addr()));
    b.wait_for(
        "!!window.bodyschemaView && bodyschemaView.live().connected",
        Duration::from_secs(30),
    );
    assert_drawn_at(
        &mut b,
        &robot,
        &full_posture(&model, &names, &start),
        "before any message",
    );

    let c = zenoh::open(zenoh_config(None, &[], std::slice::from_ref(&ep), false).unwrap())
        .wait()
        .unwrap();
    let t = Instant::now();
    while query(&c, &format!("{prefix}/info"), &[]).is_err() {
        assert!(
            t.elapsed() < Duration::from_secs(20),
            "the service never answered"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // A joint state moves the page's robot.
    let mut q = start.clone();
    q[0] = 0.1;
    c.put(
        format!("{prefix}/joint_states"),
        serde_json::to_vec(&json!({ "name": [names[0].clone()], "position_rad": [0.1] })).unwrap(),
    )
    .wait()
    .unwrap();
    b.wait_for(
        "bodyschemaView.live().jointStates === 1",
        Duration::from_secs(10),
    );
    b.pump(Duration::from_millis(100));
    assert_drawn_at(
        &mut b,
        &robot,
        &full_posture(&model, &names, &q),
        "after a joint state",
    );

    // A plain WebSocket client beside the page: the stream's own latency, without a browser.
    let (mut sock, _) = tungstenite::connect(format!("ws://{}/ws", web.local_addr())).unwrap();
    let plain = std::thread::spawn(move || {
        let mut lat = Vec::new();
        while lat.len() < 101 {
            let Ok(tungstenite::Message::Text(m)) = sock.read() else {
                continue;
            };
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_secs_f64();
            let v: serde_json::Value = serde_json::from_str(m.as_str()).unwrap();
            if v["topic"] == "trajectory" {
                lat.push(1e3 * (now - v["data"]["stamp_s"].as_f64().unwrap()));
            }
        }
        lat
    });
    let t = Instant::now();
    while web.clients() < 2 {
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "the plain client did not connect"
        );
        std::thread::sleep(Duration::from_millis(10));
    }

    // An executed reach streams its motion; the page follows it to its end.
    let hand0 = b.eval("bodyschemaView.linkSegments(0)");
    let reply = query(
        &c,
        &format!("{prefix}/reach"),
        &serde_json::to_vec(&json!({
            "targets": { "r_palm": [-300.0, 100.0, 50.0] }, "tau_s": 1.0, "execute": true
        }))
        .unwrap(),
    )
    .unwrap();
    let reply: serde_json::Value = serde_json::from_slice(&reply).unwrap();
    assert_eq!(reply["verdict"], "reached", "{reply}");
    let qf: Vec<f64> = serde_json::from_value(reply["q_rad"].clone()).unwrap();
    b.wait_for(
        "!!bodyschemaView.live().last && bodyschemaView.live().last.last",
        Duration::from_secs(20),
    );
    b.pump(Duration::from_millis(100));
    assert_drawn_at(
        &mut b,
        &robot,
        &full_posture(&model, &names, &qf),
        "at the motion's end",
    );
    let hand1 = b.eval("bodyschemaView.linkSegments(0)");
    assert_ne!(hand0, hand1, "the robot moved");
    let live = b.eval("bodyschemaView.live()");
    let n = live["trajectory"].as_u64().unwrap();
    assert_eq!(
        n, 101,
        "every sample of the 1 s motion at 100 Hz reached the page"
    );
    let mut lat: Vec<f64> = serde_json::from_value(live["latenciesMs"].clone()).unwrap();
    assert_eq!(lat.len(), 101, "and each was drawn");
    lat.sort_by(f64::total_cmp);
    let pct = |p: f64| percentile(&lat, p);
    let mut arr: Vec<f64> = serde_json::from_value(live["arrivalsMs"].clone()).unwrap();
    arr.sort_by(f64::total_cmp);
    let arrived = |p: f64| percentile(&arr, p);
    let errors: Vec<String> = serde_json::from_value(b.eval("bodyschemaView.errors")).unwrap();
    assert!(
        errors.is_empty() && b.errors.is_empty(),
        "{errors:?} {:?}",
        b.errors
    );
    assert!(
        pct(50.0) > 0.0 && pct(50.0) < 1000.0,
        "p50 {} ms",
        pct(50.0)
    );
    let mut plain = plain.join().unwrap();
    plain.sort_by(f64::total_cmp);
    let socket = |p: f64| percentile(&plain, p);
    println!(
        "plain WebSocket client: trajectory sample to its arrival p50 {:.2} ms, p99 {:.2} ms",
        socket(50.0),
        socket(99.0)
    );
    println!(
        "live page: trajectory sample (its publish time) to the frame that drew it, {} samples: \
         p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms; to its arrival in the page p50 {:.1} ms, p99 \
         {:.1} ms (antialias {})",
        lat.len(),
        pct(50.0),
        pct(99.0),
        lat[lat.len() - 1],
        arrived(50.0),
        arrived(99.0),
        b.eval("bodyschemaView.antialias")
    );
    drop(b);
    drop(web);
    service.shutdown(Duration::from_secs(2));
}

#[test]
fn reach_refuses_a_view_it_would_not_write() {
    // A pose goal and a plan write no trajectory: asked for a view, they say so and write none.
    let dir = tempfile::tempdir().unwrap();
    let page = dir.path().join("no.html");
    for (extra, flag) in [
        (
            &["--exact", "--orientation", "z:0,0,-1"][..],
            "--orientation",
        ),
        (&["--plan", "0"], "--plan"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_bodyschema"))
            .args(["reach", "--target=-300,100,50"])
            .args(extra)
            .arg("--view")
            .arg(&page)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains("--view") && err.contains(flag),
            "{flag}: {err}"
        );
        assert!(!page.exists(), "{flag}");
    }
}
