//! The ROS 2 node against an independent DDS: Eclipse Cyclone DDS's Python binding plays the rest
//! of a ROS 2 system (`tests/ros2/peer.py`), over real DDS discovery.
//!
//! Both run in a private network namespace with multicast on its loopback (as root, or in a user
//! namespace), so discovery is ROS 2's default and nothing leaves the machine. Where no namespace
//! can be made they run on the host's loopback only (the node's `--loopback-only`, Cyclone told
//! to use `lo` by unicast).
//!
//! `BODYSCHEMA_ROS2_HOST=1` forces the second way. The Python must have `cyclonedds`: `$BODYSCHEMA_PYTHON`, else `target/test-venv/bin/python`
//! (which `scripts/test-venv.sh` makes), else `python3`.
#![cfg(feature = "ros2")]

use std::path::PathBuf;
use std::process::Command;

use bodyschema::body::Body;
use serde_json::{Value, json};

fn python() -> String {
    let candidates = [
        std::env::var("BODYSCHEMA_PYTHON").ok(),
        Some(concat!(env!("CARGO_MANIFEST_DIR"), "/target/test-venv/bin/python").to_string()),
        Some("python3".to_string()),
    ];
    for p in candidates.into_iter().flatten() {
        let ok = Command::new(&p)
            .args(["-c", "import cyclonedds"])
            .output()
            .is_ok_and(|o| o.status.success());
        if ok {
            return p;
        }
    }
    panic!(
        "no Python with cyclonedds: run scripts/test.sh (it makes target/test-venv), or \
         `pip install cyclonedds` and set BODYSCHEMA_PYTHON"
    );
}

/// The prefix that runs a command in a fresh network namespace with multicast on its loopback,
/// or `None` where none can be made here.
fn namespace() -> Option<Vec<String>> {
    // BODYSCHEMA_ROS2_HOST=1 tests the host's loopback path even where a namespace can be made.
    if std::env::var_os("BODYSCHEMA_ROS2_HOST").is_some() {
        return None;
    }
    let setup = "ip link set lo up && ip link set lo multicast on";
    for flags in ["-n", "-rn"] {
        let ok = Command::new("unshare")
            .args([flags, "--", "sh", "-c", setup])
            .output()
            .is_ok_and(|o| o.status.success());
        if ok {
            return Some(
                ["unshare", flags, "--", "sh", "-c"]
                    .iter()
                    .map(|s| s.to_string())
                    .collect(),
            );
        }
    }
    None
}

/// The hand's pose at `q` by its markers (0.1 m along its axes): its position (m) and its
/// orientation as a quaternion (x, y, z, w).
fn hand_pose(pose_body: &Body, q: &[f64]) -> ([f64; 3], [f64; 4]) {
    let x = pose_body.fk(q).unwrap();
    let axis = |k: usize| nalgebra::Vector3::from(x[k]) - nalgebra::Vector3::from(x[0]);
    let r = nalgebra::Matrix3::from_columns(&[axis(1), axis(2), axis(3)]) / 0.1;
    let o = nalgebra::UnitQuaternion::from_matrix(&r);
    (x[0], [o.i, o.j, o.k, o.w])
}

fn scenario(body: &Body, pose_body: &Body) -> Value {
    let posture = body.random_postures(1, 31).remove(0);
    let goals = std::env::var("BODYSCHEMA_ROS2_GOALS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(40);
    let targets = reachable_targets(body, goals, 32);
    // A pose the hand takes at some posture, by its markers.
    let q = &pose_body.random_postures(1, 33)[0];
    let (position, quaternion) = hand_pose(pose_body, q);
    json!({
        "joint_names": body.joint_names(),
        "posture": posture,
        "targets": targets,
        "pose": {
            "position": position,
            "quaternion_xyzw": quaternion,
            "markers": pose_body.fk(q).unwrap(),
        },
        "frame": "root_link",
        // 1 MB frame_ids, as a log-flooding peer would send them.
        "flood": {"goals": 200, "frame_bytes": 1_000_000},
    })
}

/// `n` points the hand reaches: its position at `n` random postures from `seed`.
fn reachable_targets(body: &Body, n: usize, seed: u64) -> Vec<[f64; 3]> {
    body.random_postures(n, seed)
        .iter()
        .map(|q| body.fk(q).unwrap()[0])
        .collect()
}

/// Runs the peer `script` (in tests/ros2) with scenario `sc` against the node started with
/// `args`, on a domain of its own (`salt`, distinct modulo 200, tells tests of one process
/// apart): the peer's JSON
/// object, how the two met, and the domain.
fn run_peer(script: &str, sc: &Value, args: &[&str], salt: u32) -> (Value, &'static str, u32) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("scenario.json");
    std::fs::write(&file, sc.to_string()).unwrap();
    let peer = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/ros2")
        .join(script);
    let node = env!("CARGO_BIN_EXE_bodyschema");
    // Distinct salts below 200 keep tests running at once on distinct domains.
    let domain = 1 + (std::process::id() + salt) % 200;
    let py = python();
    let quote = |s: &str| format!("'{}'", s.replace('\'', "'\\''"));
    let mut node_args = vec![node];
    node_args.extend_from_slice(args);
    let (mut cmd, mode) = match namespace() {
        Some(prefix) => {
            let inner = format!(
                "ip link set lo up && ip link set lo multicast on && exec {} {} {} -- {}",
                quote(&py),
                quote(peer.to_str().unwrap()),
                quote(file.to_str().unwrap()),
                node_args
                    .iter()
                    .map(|a| quote(a))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
            let mut c = Command::new(&prefix[0]);
            c.args(&prefix[1..]).arg(inner);
            (c, "a private network namespace, multicast discovery")
        }
        None => {
            // DDS on the loopback only; a node on rmw_zenoh is given its endpoints instead.
            if !args.contains(&"--rmw") {
                node_args.push("--loopback-only");
            }
            let xml = dir.path().join("cyclone.xml");
            std::fs::write(
                &xml,
                "<CycloneDDS xmlns=\"https://cdds.io/config\"><Domain id=\"any\"><General>\
                 <Interfaces><NetworkInterface name=\"lo\"/></Interfaces>\
                 <AllowMulticast>false</AllowMulticast></General><Discovery>\
                 <ParticipantIndex>auto</ParticipantIndex>\
                 <MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>\
                 <Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery></Domain></CycloneDDS>",
            )
            .unwrap();
            let mut c = Command::new(&py);
            c.arg(&peer)
                .arg(&file)
                .arg("--")
                .args(&node_args)
                .env("CYCLONEDDS_URI", format!("file://{}", xml.display()));
            (c, "the host's loopback only, unicast discovery")
        }
    };
    let out = cmd
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("RUST_LOG", "off")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "peer failed: {}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: Value = serde_json::from_str(stdout.lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("peer output is not JSON ({e}): {stdout}"));
    (r, mode, domain)
}

/// `run_peer`, for a peer that met no error and a node that exited cleanly.
fn run_peer_ok(script: &str, sc: &Value, args: &[&str], salt: u32) -> (Value, &'static str, u32) {
    let (r, mode, domain) = run_peer(script, sc, args, salt);
    let log = r["node_log"].as_str().unwrap();
    assert!(r["error"].is_null(), "{}\nnode log:\n{log}", r["error"]);
    assert_eq!(r["node_rc"], 0, "node log:\n{log}");
    (r, mode, domain)
}

fn state(names: &[String], posture: &[f64]) -> bodyschema::ros2::msg::JointState {
    bodyschema::ros2::msg::JointState {
        header: header(),
        name: names.to_vec(),
        position: posture.to_vec(),
        velocity: vec![],
        effort: vec![],
    }
}

fn header() -> bodyschema::ros2::msg::Header {
    bodyschema::ros2::msg::Header {
        stamp: bodyschema::ros2::msg::Time::ZERO,
        frame_id: "root_link".into(),
    }
}

fn goal_at(t: [f64; 3]) -> bodyschema::ros2::msg::PointStamped {
    bodyschema::ros2::msg::PointStamped {
        header: header(),
        point: bodyschema::ros2::msg::Point {
            x: t[0],
            y: t[1],
            z: t[2],
        },
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((p / 100.0 * (sorted.len() - 1) as f64).round() as usize).min(sorted.len() - 1)]
}

#[test]
fn the_node_answers_a_cyclone_dds_peer_and_drops_bad_messages() {
    let body = Body::builtin("icub")
        .chain("right_arm_torso")
        .exact()
        .build()
        .unwrap();
    let pose_body = Body::builtin("icub")
        .chain("right_arm_torso")
        .exact()
        .pose_goals(0.1)
        .build()
        .unwrap();
    let sc = scenario(&body, &pose_body);
    // BODYSCHEMA_ROS2_GOALS and _RATE size the run for the figures (reports/docs-measurements/ros2.md).
    let rate = std::env::var("BODYSCHEMA_ROS2_RATE").unwrap_or_else(|_| "100".into());
    let rate_hz: f64 = rate.parse().unwrap();
    let node_args = [
        "ros2",
        "icub",
        "--exact",
        "--pose-goals",
        "--rate-hz",
        &rate,
    ];
    let (r, mode, domain) = run_peer_ok("peer.py", &sc, &node_args, 0);
    let log = r["node_log"].as_str().unwrap();
    // Each bad message was logged with its field and dropped; the node kept running.
    for field in [
        "dropped /joint_states: name:",
        "dropped /joint_states: position[0]:",
        "dropped /joint_states: position:",
        "dropped /bodyschema/goal: header.frame_id:",
        "dropped /bodyschema/goal: point.x:",
    ] {
        assert!(log.contains(field), "no '{field}' in the node log:\n{log}");
    }
    // The flood of 1 MB frame_ids: a few lines a second and a count, each line short.
    assert!(
        log.len() < 64 << 10,
        "the flood made {} bytes of log, {} lines",
        log.len(),
        log.lines().count()
    );
    assert!(log.lines().all(|l| l.len() < 1024), "a long line:\n{log}");
    assert!(
        log.contains("more like it") || log.contains("more lines like the last"),
        "no count of the lines held back:\n{log}"
    );
    let dropped: u64 = log
        .lines()
        .find_map(|l| {
            l.strip_prefix("stopped: ")?
                .split(", ")
                .nth(3)?
                .split(' ')
                .next()?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("no counts in the node log:\n{log}"));
    assert!(dropped > 100, "{dropped} messages dropped:\n{log}");
    assert_eq!(r["unexpected"], json!([]), "{log}");
    assert_eq!(r["missing"], 0, "{log}");
    let names: Vec<String> = body.joint_names().iter().map(|s| s.to_string()).collect();
    let posture: Vec<f64> = serde_json::from_value(sc["posture"].clone()).unwrap();
    let targets: Vec<[f64; 3]> = serde_json::from_value(sc["targets"].clone()).unwrap();
    let mut hits = 0;
    for (a, t) in r["answers"].as_array().unwrap().iter().zip(&targets) {
        assert_eq!(a["frame_id"], "root_link");
        assert_eq!(a["joint_names"], json!(names));
        assert_eq!(a["last_t_ns"], 1_000_000_000);
        assert!(a["points"].as_u64().unwrap() as f64 >= rate_hz.min(100.0));
        // Every motion starts from the joint state heard (the whole robot's, bad ones dropped).
        let first: Vec<f64> = serde_json::from_value(a["first"].clone()).unwrap();
        for (f, p) in first.iter().zip(&posture) {
            assert!((f - p).abs() < 1e-12, "{first:?} vs {posture:?}");
        }
        let last: Vec<f64> = serde_json::from_value(a["last"].clone()).unwrap();
        let x = body.true_fk(&last).unwrap()[0];
        let miss = (0..3).map(|k| (x[k] - t[k]).powi(2)).sum::<f64>().sqrt();
        hits += usize::from(miss <= 1e-3);
        assert_eq!(a["last_velocities"], json!(vec![0.0; names.len()]));
    }
    // Only reached goals are answered, and the description confirms them.
    assert_eq!(hits, targets.len());
    let pose = &r["pose_answer"];
    assert!(!pose.is_null(), "no reply to the pose goal:\n{log}");
    let last: Vec<f64> = serde_json::from_value(pose["last"].clone()).unwrap();
    let want: Vec<[f64; 3]> = serde_json::from_value(sc["pose"]["markers"].clone()).unwrap();
    let got = pose_body.true_fk(&last).unwrap();
    for (g, w) in got.iter().zip(&want) {
        let d = (0..3).map(|k| (g[k] - w[k]).powi(2)).sum::<f64>().sqrt();
        assert!(d < 2e-3, "pose marker {d} m off");
    }
    let mut lat: Vec<f64> = serde_json::from_value(r["latency_us"].clone()).unwrap();
    lat.sort_by(f64::total_cmp);
    // The planning alone, in this process, for the share DDS and the peer take.
    let mut planner = bodyschema::ros2::Planner::new(&body, "root_link", rate_hz);
    planner.joint_state(&state(&names, &posture)).unwrap();
    let mut plan: Vec<f64> = targets
        .iter()
        .map(|t| {
            let goal = goal_at(*t);
            let s = std::time::Instant::now();
            planner.goal(&goal).unwrap();
            s.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    plan.sort_by(f64::total_cmp);
    eprintln!(
        "ROS 2 over {mode}, domain {domain}: discovery {:.2} s; {} goals, goal → trajectory \
         p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; planning alone p50 {:.0} µs, p99 {:.0} µs; \
         200 goals with 1 MB frame_ids sent in {:.1} s, {dropped} messages dropped in all, {} \
         bytes of log",
        r["discovery_s"].as_f64().unwrap(),
        lat.len(),
        percentile(&lat, 50.0),
        percentile(&lat, 99.0),
        lat.last().unwrap(),
        percentile(&plan, 50.0),
        percentile(&plan, 99.0),
        r["flood_s"].as_f64().unwrap_or(f64::NAN),
        log.len(),
    );
}

#[test]
fn the_node_serves_moveit_ik_to_a_cyclone_dds_client() {
    let body = Body::builtin("icub")
        .chain("right_arm_torso")
        .exact()
        .pose_goals(0.1)
        .build()
        .unwrap();
    let names: Vec<String> = body.joint_names().iter().map(|s| s.to_string()).collect();
    let q_goal = body.random_postures(1, 41).remove(0);
    let (position, quaternion) = hand_pose(&body, &q_goal);
    // The seed 0.1 rad from the goal's posture, its joints in reverse order and one of another
    // chain among them (a whole robot's state).
    let near: Vec<f64> = q_goal
        .iter()
        .zip(body.limits())
        .map(|(q, (lo, hi))| (q + 0.1).clamp(lo, hi))
        .collect();
    let mut seed_names: Vec<String> = names.iter().rev().cloned().collect();
    let mut seed: Vec<f64> = near.iter().rev().copied().collect();
    seed_names.push("l_elbow".into());
    seed.push(0.3);
    let hand = body.point_names()[0].to_string();
    let reach = json!({
        "name": "reach", "frame": "root_link", "position": position,
        "quaternion_xyzw": quaternion, "link": hand, "seed_names": seed_names, "seed": seed,
    });
    let with = |name: &str, key: &str, v: Value| {
        let mut c = reach.clone();
        c["name"] = json!(name);
        c[key] = v;
        c
    };
    let mut nan_seed = seed.clone();
    nan_seed[0] = f64::NAN;
    let calls: usize = std::env::var("BODYSCHEMA_ROS2_IK_CALLS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(50);
    let sc = json!({
        "cases": [
            reach,
            with("frame", "frame", json!("map")),
            with("link", "link", json!("no_such_link")),
            with("unreachable", "position", json!([2.0, 0.0, 0.0])),
            // JSON has no NaN: the peer reads null as one.
            with("seed", "seed", json!(nan_seed)),
            with("collisions", "avoid_collisions", json!(true)),
        ],
        "repeat": calls,
    });
    let args = ["ros2", "icub", "--exact", "--pose-goals"];
    let (r, mode, domain) = run_peer_ok("ik_peer.py", &sc, &args, 100);
    let log = r["node_log"].as_str().unwrap();
    assert_eq!(r["missing"], 0, "requests without a reply:\n{log}");
    let replies = r["replies"].as_array().unwrap();
    let want = [
        ("reach", 1),
        ("frame", -21),
        ("link", -18),
        ("unreachable", -31),
        ("seed", -17),
        ("collisions", -22),
    ];
    for (reply, (name, val)) in replies.iter().zip(want) {
        assert_eq!(reply["name"], name);
        assert_eq!(reply["val"], val, "{name}: {reply}\nnode log:\n{log}");
        assert_eq!(reply["source"], "bodyschema");
        if val != 1 {
            assert!(
                reply["message"]
                    .as_str()
                    .unwrap()
                    .starts_with("ik_request."),
                "{name}: the message names no field: {reply}"
            );
        }
    }
    // The solution, by the body's FK at its joints, is the goal pose.
    let solved = &replies[0];
    assert_eq!(solved["names"], json!(names));
    assert_eq!(solved["frame_id"], "root_link");
    let q: Vec<f64> = serde_json::from_value(solved["position"].clone()).unwrap();
    let x = body.fk(&q).unwrap()[0];
    let miss = (0..3)
        .map(|k| (x[k] - position[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(miss <= 1e-5, "the solution is {miss:e} m from the goal");
    let [qx, qy, qz, qw] = quaternion;
    let o = bodyschema::body::Orientation::quaternion([qw, qx, qy, qz]).unwrap();
    let (turn, _) = body.pose_errors_rad(&o, &q).unwrap();
    assert!(
        turn <= 1e-5,
        "the solution is turned {turn:e} rad from the goal"
    );
    assert!(
        log.contains("/compute_ik: solved in") && log.contains("position"),
        "no solution's errors in the node log:\n{log}"
    );
    let mut rt: Vec<f64> = serde_json::from_value(r["round_trip_us"].clone()).unwrap();
    assert_eq!(rt.len(), calls);
    rt.sort_by(f64::total_cmp);
    eprintln!(
        "ROS 2 IK over {mode}, domain {domain}: discovery {:.2} s; {calls} GetPositionIK calls \
         (a pose goal seeded 0.1 rad off), round trip p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
        r["discovery_s"].as_f64().unwrap(),
        percentile(&rt, 50.0),
        percentile(&rt, 99.0),
        rt.last().unwrap(),
    );
}

const ACTION: &str = "/arm_controller/follow_joint_trajectory";

/// A scenario for `action_peer.py`: the chain's joints and limits, and `steps`.
/// The server's peer first executes a goal to `warmup` from `posture`, until one is.
fn action_scenario(
    body: &Body,
    server: bool,
    (posture, warmup): (&[f64], [f64; 3]),
    steps: Value,
    latency: &[[f64; 3]],
) -> Value {
    let limits: Vec<[f64; 2]> = body.limits().iter().map(|&(lo, hi)| [lo, hi]).collect();
    json!({
        "joint_names": body.joint_names(),
        "limits": limits,
        "frame": "root_link",
        "action": ACTION,
        "server": server,
        "warmup": {"posture": posture, "target": warmup},
        "steps": steps,
        "latency": {"targets": latency},
        "stop_running": warmup,
    })
}

/// The steps of `r` by name: each one's GoalResult (null when none came) and the action goal
/// the server took for it (null when none).
fn steps_by_name(r: &Value) -> std::collections::HashMap<String, Value> {
    r["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| (s["name"].as_str().unwrap().to_string(), s.clone()))
        .collect()
}

/// The GoalResult of the step `name` of `steps` (see `steps_by_name`), which must have one.
fn step_result(steps: &std::collections::HashMap<String, Value>, name: &str, log: &str) -> Value {
    let v = &steps[name]["result"];
    assert!(!v.is_null(), "no result for '{name}':\n{log}");
    v.clone()
}

/// The node's arguments against `action_peer.py`: the action client, which gives up on a goal
/// the server does not answer within 0.5 s.
const ACTION_ARGS: [&str; 7] = [
    "ros2",
    "icub",
    "--exact",
    "--follow-joint-trajectory",
    ACTION,
    "--action-timeout-s",
    "0.5",
];

/// `run_peer_ok` with `action_peer.py` and `ACTION_ARGS`.
fn run_action_peer(sc: &Value, salt: u32) -> (Value, &'static str, u32) {
    run_peer_ok("action_peer.py", sc, &ACTION_ARGS, salt)
}

fn icub_exact() -> Body {
    Body::builtin("icub")
        .chain("right_arm_torso")
        .exact()
        .build()
        .unwrap()
}

#[test]
fn the_node_executes_through_a_follow_joint_trajectory_server_and_answers_every_goal() {
    let body = icub_exact();
    let names: Vec<String> = body.joint_names().iter().map(|s| s.to_string()).collect();
    let posture = body.random_postures(1, 51).remove(0);
    let targets = reachable_targets(&body, 8, 52);
    let calls: usize = std::env::var("BODYSCHEMA_ROS2_ACTION_GOALS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(30);
    let latency = reachable_targets(&body, calls, 53);
    let mut whole_names = names.clone();
    whole_names.push("l_elbow".into());
    let mut whole = posture.clone();
    whole.push(0.3);
    let mut nan_state = posture.clone();
    nan_state[0] = f64::NAN;
    let abort_text = "path tolerance violated: r_elbow off by 0.21 rad";
    let goal = |name: &str, t: [f64; 3], server: &str| json!({"name": name, "kind": "goal", "target": t, "server": server});
    let steps = json!([
        {"kind": "joint_state", "names": whole_names, "positions": whole},
        goal("ok", targets[0], "succeed"),
        {"name": "abort", "kind": "goal", "target": targets[1], "server": "abort",
         "error_code": -4, "error_string": abort_text},
        goal("reject", targets[2], "reject"),
        // A goal the controller never ends, preempted by the next one.
        {"name": "hang", "kind": "goal", "target": targets[3], "server": "hang", "wait": false},
        goal("preempt", targets[4], "succeed"),
        // One cancelled on /bodyschema/cancel.
        {"name": "hang2", "kind": "goal", "target": targets[5], "server": "hang", "wait": false},
        {"kind": "cancel"},
        {"name": "unreachable", "kind": "goal", "target": [2.0, 0.0, 0.0]},
        {"name": "frame", "kind": "goal", "target": targets[0], "frame": "map"},
        // JSON has no NaN: the peer reads null as one.
        {"name": "nan", "kind": "goal", "target": [null, 0.0, 0.0]},
        {"kind": "joint_state", "names": names, "positions": nan_state, "heard": false},
        goal("stale", targets[6], "succeed"),
        {"kind": "joint_state", "names": names, "positions": posture},
        // Accepted, never ended: the node times it out after the trajectory's 1 s + 0.5 s.
        goal("no_result", targets[7], "hang"),
    ]);
    // "stale" is refused before it reaches the server: its behaviour must not be queued.
    let mut steps = steps;
    steps[12].as_object_mut().unwrap().remove("server");
    let sc = action_scenario(&body, true, (&posture, latency[0]), steps, &latency);
    let (r, mode, domain) = run_action_peer(&sc, 150);
    let log = r["node_log"].as_str().unwrap();
    assert_eq!(r["unexpected"], json!([]), "node log:\n{log}");
    let s = steps_by_name(&r);
    let result = |name: &str| step_result(&s, name, log);
    let cancels: Vec<String> = serde_json::from_value(r["cancels"].clone()).unwrap();
    let goal_id = |name: &str| s[name]["server"]["goal_id"].as_str().unwrap().to_string();

    // Executed: the controller got a valid trajectory from the heard posture to the goal, and
    // the node reports its feedback and success.
    let ok = result("ok");
    assert_eq!(ok["plan"], 0, "{ok}");
    assert_eq!(ok["execution"], 1, "{ok}");
    assert_eq!(ok["error_code"], 0);
    assert_eq!(ok["action"], ACTION);
    assert_eq!(ok["frame_id"], "root_link");
    assert_eq!(ok["goal_topic"], "/bodyschema/goal");
    assert_eq!(ok["feedback_count"], 3, "{ok}");
    assert!(
        (ok["largest_error"].as_f64().unwrap() - 0.02).abs() < 1e-12,
        "{ok}"
    );
    assert_eq!(ok["largest_error_joint"], names[2]);
    // The exact body has no posterior: no expected error (NaN on the wire).
    assert!(ok["expected_error_95"].is_null(), "{ok}");
    let sent = &s["ok"]["server"];
    assert_eq!(sent["problems"], json!([]), "{sent}");
    assert_eq!(sent["last_t_ns"], 1_000_000_000);
    assert!(sent["points"].as_u64().unwrap() >= 100);
    let last: Vec<f64> = serde_json::from_value(sent["last"].clone()).unwrap();
    let x = body.true_fk(&last).unwrap()[0];
    let miss = (0..3)
        .map(|k| (x[k] - targets[0][k]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        miss <= 1e-3,
        "the executed motion ends {miss} m from the goal"
    );
    // The controller's error, word for word.
    let abort = result("abort");
    assert_eq!(abort["execution"], 2, "{abort}");
    assert_eq!(abort["error_code"], -4);
    assert_eq!(abort["error_string"], abort_text);
    assert_eq!(abort["feedback_count"], 3);
    assert!(
        log.contains(abort_text),
        "the abort is not in the node log:\n{log}"
    );
    let reject = result("reject");
    assert_eq!(reject["execution"], 3, "{reject}");
    assert_eq!(s["reject"]["server"]["problems"], json!([]));
    // Cancelled by a newer goal, and by /bodyschema/cancel: the controller was asked to.
    let hang = result("hang");
    assert_eq!(hang["execution"], 5, "{hang}");
    assert!(
        hang["execution_reason"]
            .as_str()
            .unwrap()
            .contains("preempted"),
        "{hang}"
    );
    assert!(cancels.contains(&goal_id("hang")), "{cancels:?}");
    assert_eq!(result("preempt")["execution"], 1);
    let hang2 = result("hang2");
    assert_eq!(hang2["execution"], 5, "{hang2}");
    assert!(
        hang2["execution_reason"]
            .as_str()
            .unwrap()
            .contains("/bodyschema/cancel"),
        "{hang2}"
    );
    assert!(cancels.contains(&goal_id("hang2")), "{cancels:?}");
    // Goals the body does not plan: answered with the field and why, nothing sent.
    for (name, plan, field, words) in [
        ("unreachable", 1, "point", "out of reach"),
        ("frame", 3, "header.frame_id", "unknown frame 'map'"),
        ("nan", 3, "point.x", "not finite"),
        ("stale", 3, "joint_states.position[0]", "was dropped"),
    ] {
        let v = result(name);
        assert_eq!(v["plan"], plan, "{name}: {v}");
        assert_eq!(v["field"], field, "{name}: {v}");
        assert!(v["reason"].as_str().unwrap().contains(words), "{name}: {v}");
        assert_eq!(v["execution"], 0, "{name}: {v}");
        assert!(s[name]["server"].is_null(), "{name} reached the server");
    }
    // Accepted but never ended: timed out once the trajectory's time and the timeout passed.
    let nr = result("no_result");
    assert_eq!(nr["execution"], 4, "{nr}");
    assert!(
        nr["execution_reason"]
            .as_str()
            .unwrap()
            .contains("gave no result"),
        "{nr}"
    );
    let after = s["no_result"]["result_after_s"].as_f64().unwrap();
    assert!((1.45..4.0).contains(&after), "timed out after {after} s");
    assert!(cancels.contains(&goal_id("no_result")), "{cancels:?}");

    // The node stopped with a motion running: cancelled, and its goal answered.
    let stop = &r["stop"];
    assert_eq!(stop["result"]["execution"], 5, "{stop}\n{log}");
    assert!(
        stop["result"]["execution_reason"]
            .as_str()
            .unwrap()
            .contains("the node stopped"),
        "{stop}"
    );
    let stopped_id = stop["goal_id"].as_str().unwrap().to_string();
    assert!(cancels.contains(&stopped_id), "{cancels:?}");

    let mut lat: Vec<f64> = serde_json::from_value(r["latency_us"].clone()).unwrap();
    assert_eq!(lat.len(), calls, "{log}");
    lat.sort_by(f64::total_cmp);
    let mut send: Vec<f64> = serde_json::from_value(r["send_s"].clone()).unwrap();
    send.iter_mut().for_each(|v| *v *= 1e6);
    send.sort_by(f64::total_cmp);
    eprintln!(
        "ROS 2 FollowJointTrajectory over {mode}, domain {domain}: discovery {:.2} s; {calls} \
         goals, goal written → action goal taken by the server p50 {:.0} µs, p99 {:.0} µs, max \
         {:.0} µs; in the node, goal taken → action goal sent p50 {:.0} µs, p99 {:.0} µs",
        r["discovery_s"].as_f64().unwrap(),
        percentile(&lat, 50.0),
        percentile(&lat, 99.0),
        lat.last().unwrap(),
        percentile(&send, 50.0),
        percentile(&send, 99.0),
    );
}

#[test]
fn the_node_answers_bad_input_and_times_out_without_an_action_server() {
    let body = icub_exact();
    let names: Vec<String> = body.joint_names().iter().map(|s| s.to_string()).collect();
    let posture = body.random_postures(1, 61).remove(0);
    let targets = reachable_targets(&body, 2, 62);
    let steps = json!([
        // A joint state of another robot's joints: goals cannot start from it.
        {"kind": "joint_state", "names": ["no_such_joint"], "positions": [0.0], "heard": false},
        {"name": "unknown_joints", "kind": "goal", "target": targets[0]},
        {"kind": "joint_state", "names": names, "positions": posture},
        {"name": "timeout", "kind": "goal", "target": targets[1]},
        {"name": "pose", "kind": "pose_goal", "target": targets[1]},
        {"name": "unreachable", "kind": "goal", "target": [2.0, 0.0, 0.0]},
    ]);
    let sc = action_scenario(&body, false, (&posture, targets[0]), steps, &[]);
    let (r, _, _) = run_action_peer(&sc, 175);
    let log = r["node_log"].as_str().unwrap();
    let s = steps_by_name(&r);
    let result = |name: &str| step_result(&s, name, log);
    let u = result("unknown_joints");
    assert_eq!(u["plan"], 3, "{u}");
    assert_eq!(u["field"], "joint_states.name", "{u}");
    assert!(
        u["reason"]
            .as_str()
            .unwrap()
            .contains("no joint state of this chain heard"),
        "{u}"
    );
    // Nobody serves the action: the node says so after its timeout.
    let t = result("timeout");
    assert_eq!(t["plan"], 0, "{t}");
    assert_eq!(t["execution"], 4, "{t}");
    assert_eq!(t["action"], ACTION);
    assert!(
        t["execution_reason"]
            .as_str()
            .unwrap()
            .contains("did not answer the goal within 0.50 s"),
        "{t}"
    );
    let after = s["timeout"]["result_after_s"].as_f64().unwrap();
    assert!((0.45..3.0).contains(&after), "timed out after {after} s");
    assert!(log.contains("did not answer the goal"), "{log}");
    // A pose goal to a node without --pose-goals, and a point out of reach.
    let p = result("pose");
    assert_eq!(p["plan"], 3, "{p}");
    assert_eq!(p["field"], "pose", "{p}");
    assert_eq!(p["goal_topic"], "/bodyschema/pose_goal");
    assert!(!p["reason"].as_str().unwrap().is_empty());
    let u = result("unreachable");
    assert_eq!(u["plan"], 1, "{u}");
    assert!(
        u["reason"].as_str().unwrap().contains("out of reach"),
        "{u}"
    );
}

/// The description's pose of every frame at `q` (the body's joints; the others at home).
fn nominal_frame(body: &Body, q: &[f64], frame: &str) -> nalgebra::Isometry3<f64> {
    let chain = body.chain();
    let model = chain.model();
    let mut posture = model.home();
    for (&j, &v) in chain.joint_indices().iter().zip(q) {
        posture[j] = v;
    }
    let mut poses = vec![nalgebra::Isometry3::identity(); model.joints.len()];
    model.forward_joints(&posture, &mut poses);
    model.frame_pose(model.frame_index(frame).unwrap(), &poses)
}

/// A frame as the peer reports it: parent, translation, rotation (x, y, z, w).
fn tf_frame(frames: &Value, child: &str) -> (String, [f64; 3], nalgebra::UnitQuaternion<f64>) {
    let f = frames[child]
        .as_array()
        .unwrap_or_else(|| panic!("no frame '{child}' in {frames}"));
    let v: Vec<f64> = f[1..].iter().map(|x| x.as_f64().unwrap()).collect();
    let r = nalgebra::Quaternion::new(v[6], v[3], v[4], v[5]);
    (
        f[0].as_str().unwrap().to_string(),
        [v[0], v[1], v[2]],
        nalgebra::UnitQuaternion::from_quaternion(r),
    )
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn the_node_broadcasts_the_learnt_body_on_tf_at_the_joint_state_rate() {
    // The body `ros2 icub` runs: the iCub's right arm and torso by its shipped chain schema.
    let body = Body::builtin("icub").shipped().build().unwrap();
    let n: usize = std::env::var("BODYSCHEMA_ROS2_TF_STATES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(200);
    let postures = body.random_postures(n, 51);
    let sc = json!({
        "joint_names": body.joint_names(),
        "postures": postures,
        "period_s": 0.01,
    });
    let (r, mode, domain) = run_peer_ok("tf_peer.py", &sc, &["ros2", "icub"], 25);
    let log = r["node_log"].as_str().unwrap();
    assert!(
        log.contains("learnt frames on /tf under 'learnt/root_link'"),
        "{log}"
    );
    assert_eq!(
        r["foreign"], 0,
        "messages for no joint state of ours:\n{log}"
    );
    let per = r["per_posture"].as_array().unwrap();
    let counts: Vec<usize> = per.iter().map(|p| p.as_array().unwrap().len()).collect();
    // One TFMessage per joint state: none lost, none doubled.
    assert!(
        counts.iter().all(|&c| c == 1),
        "per joint state: {counts:?}"
    );
    let hand = body.point_names()[0].to_string();
    let (mut hand_miss, mut link_miss, mut link_turn) = (0.0f64, 0.0f64, 0.0f64);
    let mut links = 0;
    let mut lat = Vec::new();
    for (p, q) in per.iter().zip(&postures) {
        let m = &p[0];
        lat.push(m["latency_us"].as_f64().unwrap());
        let frames = &m["frames"];
        // The learnt root hangs from the nominal one, unmoved.
        let (parent, t, rot) = tf_frame(frames, "learnt/root_link");
        assert_eq!(parent, "root_link");
        assert_eq!(t, [0.0; 3]);
        assert!(rot.angle() < 1e-12);
        // The hand where the body model the node runs puts it.
        let (parent, t, _) = tf_frame(frames, &format!("learnt/{hand}"));
        assert_eq!(parent, "learnt/root_link");
        hand_miss = hand_miss.max(dist(t, body.fk(q).unwrap()[0]));
        // Every learnt frame where the description puts it: this schema is learnt to 1e-6 mm.
        for (child, v) in frames.as_object().unwrap() {
            let name = child
                .strip_prefix("learnt/")
                .unwrap_or_else(|| panic!("{child}"));
            if name == "root_link" {
                continue;
            }
            assert_eq!(v[0], "learnt/root_link", "{child}");
            let (_, t, rot) = tf_frame(frames, child);
            let nominal = nominal_frame(&body, q, name);
            link_miss = link_miss.max(dist(t, nominal.translation.vector.into()));
            link_turn = link_turn.max(rot.angle_to(&nominal.rotation));
            links += 1;
        }
    }
    assert!(
        hand_miss < 1e-9,
        "the learnt hand is {hand_miss:e} m from the model's"
    );
    assert!(links >= 2 * n, "{links} link frames in {n} messages");
    assert!(
        link_miss < 1e-6 && link_turn < 1e-4,
        "a learnt frame is {:.3} µm and {:.5}° from the description's",
        link_miss * 1e6,
        link_turn.to_degrees()
    );
    lat.sort_by(f64::total_cmp);
    eprintln!(
        "ROS 2 /tf over {mode}, domain {domain}: {n} joint states 10 ms apart → {} TFMessages \
         ({:.2} per joint state) of {} frames, the learnt root's included; joint state → /tf p50 {:.0} µs, p99 {:.0} \
         µs, max {:.0} µs; learnt frames within {:.1} µm and {:.4}° of the description",
        counts.iter().sum::<usize>(),
        counts.iter().sum::<usize>() as f64 / n as f64,
        per[0][0]["frames"].as_object().unwrap().len(),
        percentile(&lat, 50.0),
        percentile(&lat, 99.0),
        lat.last().unwrap(),
        link_miss * 1e6,
        link_turn.to_degrees(),
    );

    // An MLP schema predicts the hand's position alone: that one frame, turned as the root,
    // where the network (not the description) puts it.
    let schema = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/schemas/icub-right_arm_torso-sin3.safetensors"
    );
    let mlp = Body::builtin("icub")
        .chain("right_arm_torso")
        .schema_file(schema)
        .build()
        .unwrap();
    let postures = mlp.random_postures(20, 52);
    let sc = json!({"joint_names": mlp.joint_names(), "postures": postures, "period_s": 0.01});
    let args = [
        "ros2",
        "icub",
        "--chain",
        "right_arm_torso",
        "--schema",
        schema,
    ];
    let (r, _, _) = run_peer("tf_peer.py", &sc, &args, 50);
    let log = r["node_log"].as_str().unwrap();
    assert!(r["error"].is_null(), "{}\nnode log:\n{log}", r["error"]);
    let mut off_truth = 0.0f64;
    for (p, q) in r["per_posture"].as_array().unwrap().iter().zip(&postures) {
        assert_eq!(p.as_array().unwrap().len(), 1, "{log}");
        let frames = &p[0]["frames"];
        let names: Vec<&String> = frames.as_object().unwrap().keys().collect();
        assert_eq!(names, ["learnt/r_palm", "learnt/root_link"], "{log}");
        let (parent, t, rot) = tf_frame(frames, "learnt/r_palm");
        assert_eq!(parent, "learnt/root_link");
        assert!(rot.angle() < 1e-12);
        assert!(dist(t, mlp.fk(q).unwrap()[0]) < 1e-9);
        off_truth = off_truth.max(dist(t, mlp.true_fk(q).unwrap()[0]));
    }
    assert!(
        off_truth > 1e-5,
        "the MLP's hand is the description's ({off_truth} m)"
    );
}

/// A three-joint arm as xacro writes URDFs: comments, a `<texture/>` without a file, and the
/// `<transmission>`, `<gazebo>` and `<ros2_control>` elements the node passes over.
const ARM_URDF: &str = r#"<?xml version="1.0" ?>
<!-- =================================================================================== -->
<!-- |    This document was autogenerated by xacro from arm.urdf.xacro                   | -->
<!-- =================================================================================== -->
<robot name="arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <material name="grey"><color rgba="0.5 0.5 0.5 1.0"/><texture/></material>
  <link name="world"/>
  <link name="base_link"><visual><geometry><cylinder radius="0.05" length="0.1"/></geometry>
    <material name="grey"/></visual></link>
  <link name="upper"/>
  <link name="fore"/>
  <link name="tool0"/>
  <joint name="fixed_base" type="fixed"><parent link="world"/><child link="base_link"/></joint>
  <joint name="shoulder" type="revolute"><parent link="base_link"/><child link="upper"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="10" velocity="2"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
  <joint name="wrist" type="revolute"><parent link="fore"/><child link="tool0"/>
    <origin xyz="0.25 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
  <transmission name="t_shoulder"><type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
  </transmission>
  <gazebo><plugin name="ros2_control" filename="libgazebo_ros2_control.so"/></gazebo>
  <ros2_control name="arm" type="system"><hardware><plugin>mock/System</plugin></hardware>
    <joint name="shoulder"><command_interface name="position"/></joint></ros2_control>
</robot>
"#;

#[test]
fn the_node_takes_its_body_from_robot_description_as_a_late_joiner() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("arm.urdf");
    std::fs::write(&file, ARM_URDF).unwrap();
    // The body the node builds from the graph: base the URDF's root link, `world`.
    let body = Body::urdf(&file, "world", "tool0").exact().build().unwrap();
    let names = body.joint_names();
    let posture = vec![0.1, 0.2, 0.3];
    let target = body.fk(&[0.8, 0.6, -0.4]).unwrap()[0];
    let broken = "<robot name=\"arm\"><link name=\"world\"/><joint name=\"j\" type=\"revolute\">";
    let sc = json!({
        // One that does not parse first; robot_state_publisher then publishes a good one.
        "descriptions": [{"text": broken, "after_s": 0}, {"text": ARM_URDF, "after_s": 1.5}],
        "expect": "answer",
        "joint_names": names,
        "posture": posture,
        "target": target,
    });
    let args = ["ros2", "--tip", "tool0", "--exact", "--no-learnt-tf"];
    let (r, _, _) = run_peer_ok("description_peer.py", &sc, &args, 75);
    let log = r["node_log"].as_str().unwrap();
    assert!(
        log.contains("the description on /robot_description does not load:"),
        "no error for the broken description:\n{log}"
    );
    assert!(
        log.contains("the robot's description from /robot_description:"),
        "{log}"
    );
    assert_eq!(r["frame_id"], "world", "{log}");
    assert_eq!(r["joint_names"], json!(names));
    let first: Vec<f64> = serde_json::from_value(r["first"].clone()).unwrap();
    assert_eq!(first, posture);
    let last: Vec<f64> = serde_json::from_value(r["last"].clone()).unwrap();
    let miss = dist(body.true_fk(&last).unwrap()[0], target);
    assert!(miss < 1e-3, "the motion ends {miss} m from the goal");
    // --no-learnt-tf: the joint states moved nothing onto /tf.
    assert!(
        log.contains(" 0 learnt /tf messages") && !log.contains(" 0 joint states"),
        "{log}"
    );

    // Only a description that does not load: the node says why and gives up at its deadline.
    let sc = json!({
        "descriptions": [{"text": ARM_URDF.replace("tool0", "flange"), "after_s": 0}],
        "expect": "exit",
    });
    let args = [
        "ros2",
        "--tip",
        "tool0",
        "--exact",
        "--robot-description-timeout-s",
        "3",
    ];
    let (r, _, _) = run_peer("description_peer.py", &sc, &args, 125);
    let log = r["node_log"].as_str().unwrap();
    assert!(r["error"].is_null(), "{}\nnode log:\n{log}", r["error"]);
    assert_ne!(r["node_rc"], 0, "node log:\n{log}");
    assert!(
        log.contains("no description that loads on /robot_description within 3 s")
            && log.contains("tool0"),
        "{log}"
    );
}

#[test]
fn the_node_on_rmw_zenoh_answers_a_zenoh_peer_in_rmw_zenohs_conventions() {
    let body = icub_exact();
    let names: Vec<String> = body.joint_names().iter().map(|s| s.to_string()).collect();
    let posture = body.random_postures(1, 51).remove(0);
    // BODYSCHEMA_ROS2_ZENOH_GOALS sizes the run for the figures (reports/docs-measurements/ros2.md).
    let goals = std::env::var("BODYSCHEMA_ROS2_ZENOH_GOALS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    let targets = reachable_targets(&body, goals, 52);
    let endpoint = crate::common::free_endpoint();
    let sc = json!({
        "joint_names": names,
        "posture": posture,
        "targets": targets,
        "frame": "root_link",
        "endpoint": endpoint,
    });
    let args = [
        "ros2",
        "icub",
        "--exact",
        "--rmw",
        "zenoh",
        "--zenoh-connect",
        &endpoint,
    ];
    let (r, mode, domain) = run_peer_ok("zenoh_peer.py", &sc, &args, 10);
    let log = r["node_log"].as_str().unwrap();
    // The node's graph entities, each token exactly as rmw_zenoh writes one.
    assert_eq!(r["token_errors"], json!([]), "{log}");
    let limits = body.limits();
    let answers = r["answers"].as_array().unwrap();
    assert_eq!(answers.len(), targets.len());
    for (a, t) in answers.iter().zip(&targets) {
        assert_eq!(a["frame_id"], "root_link");
        assert_eq!(a["joint_names"], json!(names));
        let times: Vec<i64> = serde_json::from_value(a["times_ns"].clone()).unwrap();
        assert_eq!(times[0], 0);
        assert!(times.windows(2).all(|w| w[1] > w[0]), "{times:?}");
        let positions: Vec<Vec<f64>> = serde_json::from_value(a["positions"].clone()).unwrap();
        assert_eq!(positions.len(), times.len());
        // From the joint state sent, never past a limit, ending at rest on the goal.
        for (f, p) in positions[0].iter().zip(&posture) {
            assert!((f - p).abs() < 1e-12, "{:?} vs {posture:?}", positions[0]);
        }
        for q in &positions {
            for (v, (lo, hi)) in q.iter().zip(&limits) {
                assert!(*lo <= *v && *v <= *hi, "{v} outside [{lo}, {hi}]");
            }
        }
        assert_eq!(a["last_velocities"], json!(vec![0.0; names.len()]));
        let x = body.true_fk(positions.last().unwrap()).unwrap()[0];
        let miss = (0..3).map(|k| (x[k] - t[k]).powi(2)).sum::<f64>().sqrt();
        assert!(miss <= 1e-3, "the motion ends {miss} m from its goal");
    }
    // Every goal answered: reached ones with their send time, the far one as unreachable; the
    // payload that is not CDR dropped and logged.
    let far = &r["far_result"];
    assert_eq!(far["plan"], 1, "{far}");
    assert_eq!(far["field"], "point");
    assert_eq!(far["goal_topic"], "/bodyschema/goal");
    let plans: Vec<u8> = serde_json::from_value(r["results_plans"].clone()).unwrap();
    assert_eq!(plans.iter().filter(|p| **p == 0).count(), targets.len());
    assert_eq!(r["trajectory_count"], targets.len());
    assert!(
        log.contains("dropped a message on /bodyschema/goal: cannot decode it"),
        "{log}"
    );
    // Each sample carries rmw_zenoh's attachment: its sequence from 1, a current source time,
    // one GID per publisher, the XXH3-128 of its token as rmw_zenoh derives it.
    let mut gids = Vec::new();
    for (topic, n) in [
        ("/bodyschema/joint_trajectory", targets.len()),
        ("/bodyschema/goal_result", targets.len() + 1),
    ] {
        let c = &r["attachments"][topic];
        assert_eq!(c["decoded"], true, "{topic}: {c}");
        let g = c["gids"].as_array().unwrap();
        assert_eq!(g.len(), 1, "{topic}: {c}");
        assert_eq!(
            g[0], c["gid_of_token"],
            "{topic}: not rmw_zenoh's GID of its token"
        );
        gids.push(g[0].clone());
        let seq: Vec<i64> = serde_json::from_value(c["sequence"].clone()).unwrap();
        assert_eq!(seq, (1..=n as i64).collect::<Vec<_>>(), "{topic}");
        assert!(c["time_within_s"].as_f64().unwrap() < 60.0, "{topic}: {c}");
    }
    assert_ne!(gids[0], gids[1]);
    let mut lat: Vec<f64> = serde_json::from_value(r["latency_ms"].clone()).unwrap();
    lat.sort_by(f64::total_cmp);
    eprintln!(
        "ROS 2 on rmw_zenoh over {mode}, domain {domain}: discovery {:.2} s; {} goals, goal → \
         trajectory p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        r["discovery_s"].as_f64().unwrap(),
        lat.len(),
        percentile(&lat, 50.0),
        percentile(&lat, 99.0),
        lat.last().unwrap(),
    );
}
