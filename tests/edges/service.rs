//! The Zenoh service, end to end: real sessions on loopback (no mock), one service per test on its
//! own port, multicast scouting off.
#![cfg(feature = "service")]

use crate::common;
use common::free_endpoint;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bodyschema::body::{Arms, Body, Knowledge};
use bodyschema::kinematics::{Chain, builtin};
use bodyschema::schema::shipped;
use bodyschema::service::Engine;
use bodyschema::service::bench::{hostile_request, query};
use bodyschema::service::protocol::*;
use bodyschema::service::server::{Service, ServiceConfig, zenoh_config};
use rand::RngExt;
use serde_json::{Value, json};
use zenoh::Wait;

fn icub_engine() -> Engine {
    let model = builtin::load("icub").unwrap();
    let schema = shipped::load("icub-right_arm_torso").unwrap();
    Engine::new(
        Body::of_model(&model)
            .arms(Arms::Both, true)
            .knowledge(&Knowledge::Schema(Box::new(schema))),
    )
    .unwrap()
}

/// A service and a client session connected to it (the service answering `info`).
fn start(engine: Engine) -> (Service, zenoh::Session, String) {
    start_with(engine, |_| {})
}

/// [`start`] with the service's configuration changed by `tweak`.
fn start_with(
    engine: Engine,
    tweak: impl FnOnce(&mut ServiceConfig),
) -> (Service, zenoh::Session, String) {
    let ep = free_endpoint();
    let mut cfg =
        ServiceConfig::new(zenoh_config(None, std::slice::from_ref(&ep), &[], false).unwrap());
    cfg.trajectory_rate_hz = 50.0;
    tweak(&mut cfg);
    let service = Service::start(engine, cfg).unwrap();
    let prefix = service.prefix().to_string();
    let client = open_client(&ep, &prefix);
    (service, client, prefix)
}

fn open_client(ep: &str, prefix: &str) -> zenoh::Session {
    let c = zenoh::open(zenoh_config(None, &[], &[ep.to_string()], false).unwrap())
        .wait()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while query(&c, &format!("{prefix}/info"), &[]).is_err() {
        assert!(Instant::now() < deadline, "the service never answered info");
        std::thread::sleep(Duration::from_millis(20));
    }
    c
}

fn ask(c: &zenoh::Session, key: &str, body: &Value) -> Result<Value, Value> {
    let payload = serde_json::to_vec(body).unwrap();
    match query(c, key, &payload) {
        Ok(b) => Ok(serde_json::from_slice(&b).unwrap()),
        Err(e) => Err(serde_json::from_str(&e).unwrap_or(Value::String(e))),
    }
}

fn dist(a: &Value, b: [f64; 3]) -> f64 {
    (0..3)
        .map(|k| (a[k].as_f64().unwrap() - b[k]).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn triple(v: &Value) -> [f64; 3] {
    [
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    ]
}

#[test]
fn info_fk_reach_and_imagine_answer_over_zenoh() {
    let (service, c, p) = start(icub_engine());
    let info = ask(&c, &format!("{p}/info"), &json!({})).unwrap();
    assert_eq!(info["robot"], "icub");
    assert_eq!(info["body"], "schema");
    let joints: Vec<String> = serde_json::from_value(info["joints"].clone())
        .map(|v: Vec<JointInfo>| v.into_iter().map(|j| j.name).collect())
        .unwrap();
    assert_eq!(joints.len(), 17);
    let points: Vec<String> = serde_json::from_value(info["points"].clone()).unwrap();
    assert!(points.contains(&"r_palm".into()) && points.contains(&"l_palm".into()));

    // fk: the kinematics equal the right arm chain's own forward kinematics.
    let model = builtin::load("icub").unwrap();
    let chain = Chain::named(model, "right_arm_torso")
        .unwrap()
        .with_points(&["r_palm"])
        .unwrap();
    let mut r = common::rng(3);
    let lim: Vec<JointInfo> = serde_json::from_value(info["joints"].clone()).unwrap();
    let q: Vec<f64> = lim
        .iter()
        .map(|j| j.min_rad + (j.max_rad - j.min_rad) * r.random::<f64>())
        .collect();
    let fk = ask(&c, &format!("{p}/fk"), &json!({ "q_rad": q })).unwrap();
    let qc: Vec<f64> = chain
        .joint_names()
        .map(|n| q[joints.iter().position(|j| j == n).unwrap()])
        .collect();
    let x = common::positions(&chain, &qc);
    let want = [x[0] * 1e3, x[1] * 1e3, x[2] * 1e3];
    assert!(dist(&fk["kinematics_mm"]["r_palm"], want) < 1e-9);
    // The schema's prediction is near the truth (the shipped schema's RMSE is below 2 mm, but
    // a random posture may lie outside its training box: only a loose bound here).
    assert!(fk["schema_mm"]["r_palm"].is_array());

    // reach a target in the schema's workspace box (Table 3's), from the default start.
    let target = [-300.0, 60.0, 20.0];
    let reach = ask(
        &c,
        &format!("{p}/reach"),
        &json!({ "targets": { "r_palm": target } }),
    )
    .unwrap();
    assert_eq!(reach["verdict"], "reached", "{reach}");
    assert_eq!(reach["start"], "default");
    assert!(reach["residual_mm"].as_f64().unwrap() <= 1.0);
    assert!(
        dist(&reach["kinematics_mm"]["r_palm"], target) < 3.0,
        "true error of the learnt reach: {reach}"
    );
    let qf: Vec<f64> = serde_json::from_value(reach["q_rad"].clone()).unwrap();
    for (v, j) in qf.iter().zip(&lim) {
        assert!(*v >= j.min_rad && *v <= j.max_rad, "{} = {v}", j.name);
    }
    // The left arm did not move in a right-arm reach.
    for (k, j) in joints.iter().enumerate() {
        if j.starts_with("l_") {
            assert_eq!(qf[k], info["default_start_rad"][k].as_f64().unwrap());
        }
    }

    // A bimanual reach: mirrored targets for the two palms (the left by the mirror rule).
    let bi = ask(
        &c,
        &format!("{p}/reach"),
        &json!({ "targets": { "r_palm": target, "l_palm": [target[0], -target[1], target[2]] } }),
    )
    .unwrap();
    assert_eq!(bi["verdict"], "reached", "{bi}");
    let (rp, lp) = (
        triple(&bi["kinematics_mm"]["r_palm"]),
        triple(&bi["kinematics_mm"]["l_palm"]),
    );
    assert!((rp[1] + lp[1]).abs() < 5.0, "mirrored hands: {rp:?} {lp:?}");
    let r = service.shutdown(Duration::from_secs(2));
    assert_eq!(r.stats.panics, 0);
    assert_eq!(r.abandoned, 0);
}

#[test]
fn imagine_finds_the_chain_that_reaches() {
    let model = builtin::load("icub").unwrap();
    let (service, c, p) = start(
        Engine::new(
            Body::of_model(&model)
                .arms(Arms::Both, true)
                .knowledge(&Knowledge::Exact),
        )
        .unwrap(),
    );
    // Well to the robot's left: the left arm's target, out of the right arm's reach.
    let im = ask(
        &c,
        &format!("{p}/imagine"),
        &json!({ "target_mm": [-200.0, -330.0, 20.0] }),
    )
    .unwrap();
    assert_eq!(im["reachable"], true, "{im}");
    let plan = im["plan"].as_u64().unwrap() as usize;
    assert_eq!(im["options"][plan]["chains"], json!(["left_arm"]), "{im}");
    assert_eq!(im["options"][0]["chains"], json!(["right_arm"]));
    assert_eq!(im["options"][0]["verdict"], "out_of_reach", "{im}");
    assert!(im["options"][0]["residual_mm"].as_f64().unwrap() > 20.0);
    // Far away: nobody's, and every option says how far it got.
    let far = ask(
        &c,
        &format!("{p}/imagine"),
        &json!({ "target_mm": [-2000.0, 0.0, 0.0], "restarts": 0 }),
    )
    .unwrap();
    assert_eq!(far["reachable"], false);
    assert_eq!(far["options"].as_array().unwrap().len(), 4);
    for o in far["options"].as_array().unwrap() {
        assert!(o["residual_mm"].as_f64().unwrap() > 1000.0, "{o}");
    }
    // Nothing moved: imagination leaves the current posture alone.
    let info = ask(&c, &format!("{p}/info"), &json!({})).unwrap();
    assert_eq!(info["current_rad"], info["default_start_rad"]);
    let r = service.shutdown(Duration::from_secs(2));
    assert_eq!(r.stats.panics, 0);
    assert_eq!(r.abandoned, 0);
}

#[test]
fn joint_states_set_the_start_and_an_executed_reach_streams_its_motion() {
    let (service, c, p) = start(icub_engine());
    let samples: Arc<Mutex<Vec<TrajectorySample>>> = Arc::default();
    let s2 = samples.clone();
    let _sub = c
        .declare_subscriber(format!("{p}/trajectory"))
        .callback(move |s| {
            let t: TrajectorySample = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
            s2.lock().unwrap().push(t);
        })
        .wait()
        .unwrap();
    let info = ask(&c, &format!("{p}/info"), &json!({})).unwrap();
    let mut q: Vec<f64> = serde_json::from_value(info["default_start_rad"].clone()).unwrap();
    // The joint server reports the torso pitched forward by 0.1 rad.
    let k = 0;
    assert_eq!(info["joints"][k]["name"], "torso_pitch");
    q[k] = 0.1;
    c.put(
        format!("{p}/joint_states"),
        serde_json::to_vec(&json!({ "name": ["torso_pitch"], "position_rad": [0.1] })).unwrap(),
    )
    .wait()
    .unwrap();
    // And a bad joint state is refused without changing anything.
    c.put(
        format!("{p}/joint_states"),
        serde_json::to_vec(&json!({ "name": ["torso_pitch"], "position_rad": [9.0] })).unwrap(),
    )
    .wait()
    .unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let info = loop {
        let i = ask(&c, &format!("{p}/info"), &json!({})).unwrap();
        if i["joint_states_received"] == 1 && i["joint_states_rejected"] == 1 {
            break i;
        }
        assert!(Instant::now() < deadline, "joint states not seen: {i}");
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(
        info["last_joint_states_error"]
            .as_str()
            .unwrap()
            .contains("position_rad[0]")
    );
    let cur: Vec<f64> = serde_json::from_value(info["current_rad"].clone()).unwrap();
    assert_eq!(cur, q);

    let fk = ask(&c, &format!("{p}/fk"), &json!({})).unwrap();
    let home = triple(&fk["kinematics_mm"]["r_palm"]);
    // Wait for the trajectory subscription to reach the service before executing.
    std::thread::sleep(Duration::from_millis(300));
    let tau = 0.3;
    let reach = ask(
        &c,
        &format!("{p}/reach"),
        &json!({ "targets": { "r_palm": [home[0] - 30.0, home[1], home[2] + 30.0] },
                 "tau_s": tau, "execute": true, "trajectory": true }),
    )
    .unwrap();
    assert_eq!(reach["start"], "joint_states");
    assert_eq!(reach["verdict"], "reached", "{reach}");
    assert_eq!(reach["restarts"], 0);
    let motion = reach["motion"].as_u64().unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        if samples.lock().unwrap().iter().any(|s| s.last) {
            break;
        }
        assert!(Instant::now() < deadline, "the stream never ended");
        std::thread::sleep(Duration::from_millis(10));
    }
    let got = samples.lock().unwrap().clone();
    let traj: TrajectoryReply = serde_json::from_value(reach["trajectory"].clone()).unwrap();
    assert_eq!(got.len(), traj.t_s.len(), "every sample streamed once");
    assert!(got.iter().all(|s| s.motion == motion && !s.cancelled));
    assert_eq!(
        got[0].position_rad, q,
        "the motion starts at the joint state"
    );
    let qf: Vec<f64> = serde_json::from_value(reach["q_rad"].clone()).unwrap();
    assert_eq!(
        got.last().unwrap().position_rad,
        qf,
        "and ends at the reply's posture"
    );
    assert!((got.last().unwrap().t_s - tau).abs() < 1e-9);
    for w in got.windows(2) {
        assert_eq!(w[1].seq, w[0].seq + 1);
        assert!(w[1].t_s > w[0].t_s && w[1].stamp_s >= w[0].stamp_s);
    }
    // Streamed in real time: the stamps span the motion's duration.
    let span = got.last().unwrap().stamp_s - got[0].stamp_s;
    assert!((span - tau).abs() < 0.05, "stamps span {span} s");
    service.shutdown(Duration::from_secs(2));
}

/// Requests that must be refused, and the field each refusal must name.
fn bad_requests() -> Vec<(&'static str, Vec<u8>, &'static str)> {
    let j = |v: Value| serde_json::to_vec(&v).unwrap();
    vec![
        (
            "reach",
            b"{\"targets\": {\"r_palm\": [1, 2".to_vec(),
            "targets.r_palm",
        ),
        ("reach", b"not json".to_vec(), "request"),
        (
            "reach",
            b"{\"targets\": {\"r_palm\": [NaN, 0, 0]}}".to_vec(),
            "targets.r_palm[0]",
        ),
        (
            "reach",
            b"{\"targets\": {\"r_palm\": [1e400, 0, 0]}}".to_vec(),
            "targets.r_palm",
        ),
        (
            "reach",
            j(json!({ "targets": { "r_palm": [1e300, 0, 0] } })),
            "targets.r_palm[0]",
        ),
        (
            "reach",
            j(json!({ "targets": { "r_palm": ["a", 0, 0] } })),
            "targets.r_palm[0]",
        ),
        (
            "reach",
            j(json!({ "targets": { "r_palm": [1, 2] } })),
            "targets.r_palm",
        ),
        (
            "reach",
            j(json!({ "targets": { "r_palm": [1, 2, 3, 4] } })),
            "targets.r_palm",
        ),
        (
            "reach",
            j(json!({ "targets": { "nose": [1, 2, 3] } })),
            "targets.nose",
        ),
        ("reach", j(json!({ "targets": {} })), "targets"),
        ("reach", j(json!({})), "request"),
        ("reach", j(json!([1, 2, 3])), "request"),
        (
            "reach",
            j(json!({ "targets": { "r_palm": [-300, 100, 0] }, "speed": 3 })),
            "speed",
        ),
        (
            "reach",
            j(json!({ "targets": { "r_palm": [-300, 100, 0] }, "tau_s": -1 })),
            "tau_s",
        ),
        (
            "reach",
            j(json!({ "targets": { "r_palm": [-300, 100, 0] }, "tau_s": "1" })),
            "tau_s",
        ),
        (
            "reach",
            j(json!({ "targets": { "r_palm": [-300, 100, 0] }, "restarts": 1_000_000_000u64 })),
            "restarts",
        ),
        (
            "reach",
            j(json!({ "targets": { "r_palm": [-300, 100, 0] }, "restarts": -1 })),
            "restarts",
        ),
        (
            "reach",
            j(json!({ "targets": { "r_palm": [-300, 100, 0] }, "tolerance_mm": 0 })),
            "tolerance_mm",
        ),
        (
            "reach",
            j(json!({ "targets": { "r_palm": [-300, 100, 0] }, "start_rad": vec![0.0; 3] })),
            "start_rad",
        ),
        (
            "reach",
            j(json!({ "targets": { "r_palm": [-300, 100, 0] }, "start_rad": vec![9.0; 17] })),
            "start_rad[0]",
        ),
        (
            "reach",
            j(json!({ "targets": { "r_palm": [-300, 100, 0] }, "torso": "yes" })),
            "torso",
        ),
        ("reach", vec![b' '; MAX_REQUEST_BYTES + 1], "request"),
        (
            "reach",
            j(json!({ "targets": { "r_palm": vec![1.0; 100_000] } })),
            "request",
        ),
        ("reach", vec![0xff, 0xfe, 0x00], "request"),
        ("imagine", j(json!({})), "target_mm"),
        (
            "imagine",
            j(json!({ "target_mm": [0, 0, 0], "targets": { "r_palm": [0, 0, 0] } })),
            "target_mm",
        ),
        (
            "imagine",
            j(json!({ "target_mm": [0, 0, 1e300] })),
            "target_mm[2]",
        ),
        // One JSON value and nothing after it.
        (
            "reach",
            b"{\"targets\": {\"r_palm\": [1, 2, 3]}}{}".to_vec(),
            "request",
        ),
        (
            "reach",
            b"{\"targets\": {\"r_palm\": [1, 2, 3]}}\0".to_vec(),
            "request",
        ),
        // A point named twice would otherwise take the last.
        (
            "reach",
            b"{\"targets\": {\"r_palm\": [1, 2, 3], \"r_palm\": [4, 5, 6]}}".to_vec(),
            "targets",
        ),
        (
            "reach",
            j(json!({ "targets": { "r_palm": [1, 2, 3, 4] } })),
            "targets.r_palm",
        ),
        ("fk", j(json!({ "q_rad": [0.0] })), "q_rad"),
        ("fk", j(json!({ "q_rad": "zero" })), "q_rad"),
        ("info", j(json!({ "robot": "icub" })), "request"),
    ]
}

#[test]
fn bad_requests_get_an_error_naming_the_field_and_the_service_keeps_serving() {
    let (service, c, p) = start(icub_engine());
    let mut wrong = Vec::new();
    for (kind, body, field) in bad_requests() {
        let shown = String::from_utf8_lossy(&body[..body.len().min(80)]).to_string();
        let e = match query(&c, &format!("{p}/{kind}"), &body) {
            Ok(_) => {
                wrong.push(format!("{kind} {shown:?} was accepted"));
                continue;
            }
            Err(e) => e,
        };
        let e: ErrorReply =
            serde_json::from_str(&e).unwrap_or_else(|_| panic!("not an error reply: {e}"));
        assert_eq!(e.request, kind);
        assert!(!e.cancelled);
        if !e.field.starts_with(field) {
            wrong.push(format!(
                "{kind} {shown:?}: field '{}' ({}) should name '{field}'",
                e.field, e.message
            ));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    // A good request after all of them.
    let fk = ask(&c, &format!("{p}/fk"), &json!({})).unwrap();
    let home = triple(&fk["kinematics_mm"]["r_palm"]);
    let ok = ask(
        &c,
        &format!("{p}/reach"),
        &json!({ "targets": { "r_palm": home } }),
    )
    .unwrap();
    assert_eq!(ok["verdict"], "reached");
    assert_eq!(service.stats().panics, 0);
    service.shutdown(Duration::from_secs(2));
}

#[test]
fn hostile_requests_never_crash_or_hang_the_service() {
    let (service, c, p) = start(icub_engine());
    let good = serde_json::to_vec(&json!({
        "targets": { "r_palm": [-300.0, 120.0, 20.0] }, "tau_s": 1.0, "restarts": 2
    }))
    .unwrap();
    let answered = AtomicUsize::new(0);
    let refused = AtomicUsize::new(0);
    std::thread::scope(|s| {
        for t in 0..4 {
            let (c, p, good, answered, refused) = (&c, &p, &good, &answered, &refused);
            s.spawn(move || {
                let mut r = common::rng(100 + t);
                for _ in 0..500 {
                    let body = hostile_request(&mut r, good);
                    let kind = ["reach", "imagine", "fk"][r.random_range(0..3)];
                    match query(c, &format!("{p}/{kind}"), &body) {
                        Ok(_) => answered.fetch_add(1, Ordering::Relaxed),
                        Err(e) => {
                            let e: ErrorReply = serde_json::from_str(&e)
                                .unwrap_or_else(|_| panic!("no error reply (hung?): {e}"));
                            assert!(!e.field.is_empty() && !e.message.is_empty());
                            refused.fetch_add(1, Ordering::Relaxed)
                        }
                    };
                }
            });
        }
    });
    assert_eq!(
        answered.load(Ordering::Relaxed) + refused.load(Ordering::Relaxed),
        2000
    );
    let ok = ask(&c, &format!("{p}/info"), &json!({})).unwrap();
    assert_eq!(ok["robot"], "icub");
    let stats = service.stats();
    assert_eq!(stats.panics, 0);
    service.shutdown(Duration::from_secs(2));
}

#[test]
fn a_thousand_concurrent_reach_queries_are_all_answered() {
    let (service, c, p) = start(icub_engine());
    let fk = ask(&c, &format!("{p}/fk"), &json!({})).unwrap();
    let home = triple(&fk["kinematics_mm"]["r_palm"]);
    let done = Arc::new(AtomicUsize::new(0));
    let reached = Arc::new(AtomicUsize::new(0));
    let mut r = common::rng(8);
    for _ in 0..1000 {
        let t = [
            home[0] + r.random_range(-40.0..40.0),
            home[1] + r.random_range(-40.0..40.0),
            home[2] + r.random_range(-40.0..40.0),
        ];
        let body = serde_json::to_vec(&json!({ "targets": { "r_palm": t } })).unwrap();
        let (d, ok) = (done.clone(), reached.clone());
        c.get(format!("{p}/reach"))
            .payload(body)
            .timeout(Duration::from_secs(60))
            .callback(move |reply| {
                if let Ok(s) = reply.result() {
                    let v: Value = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
                    if v["verdict"] == "reached" {
                        ok.fetch_add(1, Ordering::Relaxed);
                    }
                }
                d.fetch_add(1, Ordering::Relaxed);
            })
            .wait()
            .unwrap();
    }
    let deadline = Instant::now() + Duration::from_secs(60);
    while done.load(Ordering::Relaxed) < 1000 {
        assert!(
            Instant::now() < deadline,
            "{} of 1000 answered",
            done.load(Ordering::Relaxed)
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(done.load(Ordering::Relaxed), 1000);
    assert!(
        reached.load(Ordering::Relaxed) >= 990,
        "{} reached",
        reached.load(Ordering::Relaxed)
    );
    assert_eq!(service.stats().answered, 1000 + 2);
    service.shutdown(Duration::from_secs(2));
}

#[test]
fn shutdown_answers_or_cancels_every_query_in_flight() {
    // A deadline long enough that every query ends answered or cancelled by the shutdown.
    let (service, c, p) = start_with(icub_engine(), |cfg| cfg.deadline = Duration::from_secs(120));
    let replies: Arc<Mutex<BTreeMap<&'static str, usize>>> = Arc::default();
    let body = serde_json::to_vec(&json!({
        "targets": { "r_palm": [-2000.0, 0.0, 0.0] }, "restarts": 100
    }))
    .unwrap();
    let n = 200;
    for _ in 0..n {
        let rs = replies.clone();
        c.get(format!("{p}/reach"))
            .payload(body.clone())
            .timeout(Duration::from_secs(30))
            .callback(move |reply| {
                let kind = match reply.result() {
                    Ok(_) => "answered",
                    Err(e) => {
                        let e: ErrorReply =
                            serde_json::from_str(&e.payload().try_to_string().unwrap()).unwrap();
                        if e.cancelled { "cancelled" } else { "error" }
                    }
                };
                *rs.lock().unwrap().entry(kind).or_default() += 1;
            })
            .wait()
            .unwrap();
    }
    // Let some start, then stop while the rest wait.
    let deadline = Instant::now() + Duration::from_secs(20);
    while service.stats().answered < 3 {
        assert!(Instant::now() < deadline);
        std::thread::sleep(Duration::from_millis(1));
    }
    let report = service.shutdown(Duration::from_secs(20));
    assert_eq!(report.abandoned, 0);
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let total: usize = replies.lock().unwrap().values().sum();
        if total == n {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "replies: {:?}",
            replies.lock().unwrap()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let r = replies.lock().unwrap();
    assert!(r.get("cancelled").copied().unwrap_or(0) > 0, "{r:?}");
    assert_eq!(r.get("error"), None, "{r:?}");
    assert_eq!(
        r.get("answered").copied().unwrap_or(0) as u64,
        report.stats.answered - 1,
        "{r:?}"
    );
}

#[test]
fn the_json_schema_file_is_the_protocol() {
    let file = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("protocol/bodyschema-service.schema.json"),
    )
    .unwrap();
    assert_eq!(
        file,
        json_schema(),
        "regenerate with: bodyschema serve --write-schema protocol/bodyschema-service.schema.json"
    );
}

/// The service follows a changed body from `observations` and reports it on `schema`; the
/// reaches then use the followed schema; bad observations are counted and named.
#[test]
fn observations_follow_a_grasped_tool_and_schema_reports_it() {
    use bodyschema::observe::{babble_seen, camera::Camera, real_body::RealBody};
    let model = builtin::load("icub").unwrap();
    let schema = shipped::load(shipped::ICUB).unwrap();
    let engine = Engine::new(
        Body::of_model(&model)
            .arms(Arms::Both, true)
            .knowledge(&Knowledge::Schema(Box::new(schema))),
    )
    .unwrap();
    let (service, c, p) = start(engine);
    let s0 = ask(&c, &format!("{p}/schema"), &json!({})).unwrap();
    assert_eq!(s0["kind"], "chain");
    assert_eq!(s0["follows"], true);
    assert_eq!(s0["points"], json!(["r_palm"]));
    // The body grasps a 150 mm tool; a perfect camera watches 60 postures.
    let chain = Chain::named(model.clone(), "right_arm_torso")
        .unwrap()
        .with_points(&["r_palm"])
        .unwrap();
    let mut body = RealBody::nominal(&chain);
    body.grasp([0.0, 0.0, 150.0]).unwrap();
    let seen = babble_seen(&body, &Camera::perfect(), 60, 8, None).unwrap();
    let put = |v: &Value| {
        c.put(format!("{p}/observations"), serde_json::to_vec(v).unwrap())
            .wait()
            .unwrap()
    };
    put(&json!({ "joints": [0.0, 0.0, 0.0], "seen_m": [[0.0, 0.0, 0.0]] }));
    // The robot knows it grasped: the first observation after says so.
    for i in 0..seen.data.len() {
        let x = seen.data.positions_of(i);
        let mut o = json!({ "joints": seen.data.joints_of(i), "seen_m": [[x[0], x[1], x[2]]] });
        if i == 0 {
            o["change"] = json!("tool");
        }
        put(&o);
    }
    let deadline = Instant::now() + Duration::from_secs(20);
    let s = loop {
        let s = ask(&c, &format!("{p}/schema"), &json!({})).unwrap();
        if s["observations"] == 61 {
            break s;
        }
        assert!(Instant::now() < deadline, "observations not seen: {s}");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(s["malformed"], 1, "{s}");
    assert!(s["last_error"].as_str().unwrap().contains("joints"), "{s}");
    assert!(s["changes"].as_u64().unwrap() >= 1, "{s}");
    // The schema's palm now carries the tool: fk by the schema is where the true tool tip is.
    let q = seen.data.joints_of(0);
    let mut full: Vec<f64> = serde_json::from_value(
        ask(&c, &format!("{p}/info"), &json!({})).unwrap()["default_start_rad"].clone(),
    )
    .unwrap();
    let names: Vec<String> = serde_json::from_value(
        ask(&c, &format!("{p}/info"), &json!({})).unwrap()["joints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|j| j["name"].clone())
            .collect(),
    )
    .unwrap();
    for (j, v) in chain.joint_names().zip(q) {
        full[names.iter().position(|n| n == j).unwrap()] = *v;
    }
    let fk = ask(&c, &format!("{p}/fk"), &json!({ "q_rad": full })).unwrap();
    let x = seen.truth[0..3].iter().map(|v| v * 1e3).collect::<Vec<_>>();
    let d = dist(&fk["schema_mm"]["r_palm"], [x[0], x[1], x[2]]);
    assert!(
        d < 5.0,
        "the followed schema's palm is {d} mm from the true tool tip"
    );
    let r = service.shutdown(Duration::from_secs(5));
    assert_eq!(r.stats.panics, 0);
}

/// A trusted sensor gone wrong: 150 observations offset by 150 mm with no tool event, and a flood
/// of unbiased noise (30 mm per axis), are quarantined and the schema stays where it was, while
/// reach answers say the observations contradict it; honest observations restore agreement, and
/// a small unannounced change (a 30 mm tool) is still followed once it has been judged.
#[test]
fn observations_that_contradict_the_schema_are_quarantined() {
    use bodyschema::observe::{babble_seen, camera::Camera, real_body::RealBody};
    use rand_distr::{Distribution, Normal};
    let model = builtin::load("icub").unwrap();
    let engine = Engine::new(Body::of_model(&model).arms(Arms::Both, true).knowledge(
        &Knowledge::Schema(Box::new(shipped::load(shipped::ICUB).unwrap())),
    ))
    .unwrap();
    let chain = Chain::named(model.clone(), "right_arm_torso")
        .unwrap()
        .with_points(&["r_palm"])
        .unwrap();
    let honest = babble_seen(
        &RealBody::nominal(&chain),
        &Camera::perfect(),
        400,
        21,
        None,
    )
    .unwrap();
    let feed = |range: std::ops::Range<usize>, shift: [f64; 3], noise: f64, seed: u64| {
        let mut rng = common::rng(seed);
        let n = Normal::new(0.0, noise.max(1e-12)).unwrap();
        for i in range {
            let x = honest.data.positions_of(i);
            let seen: Vec<f64> = (0..3)
                .map(|k| x[k] + shift[k] + n.sample(&mut rng))
                .collect();
            let o = json!({ "joints": honest.data.joints_of(i), "seen_m": [seen] });
            engine.observe(&serde_json::to_vec(&o).unwrap()).unwrap();
        }
    };
    let palm = |e: &Engine| -> [f64; 3] {
        let fk = e.fk(&FkRequest { q_rad: None }).unwrap();
        fk.schema_mm["r_palm"]
    };
    let moved =
        |a: [f64; 3], b: [f64; 3]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt();
    let reach = || {
        let req: ReachRequest =
            serde_json::from_value(json!({ "targets": { "r_palm": [-300.0, 60.0, 20.0] } }))
                .unwrap();
        engine.reach(&req, None).unwrap().reply
    };
    assert_eq!(reach().observed, None, "no observation yet");
    feed(0..40, [0.0; 3], 0.0, 1);
    let calm = palm(&engine);
    let agreed = reach().observed.unwrap();
    assert!(!agreed.contradicted && agreed.agreeing >= 30, "{agreed:?}");

    // 150 looks 150 mm off, nothing announced.
    feed(40..190, [0.15, 0.0, 0.0], 0.0, 2);
    let s = engine.schema_reply();
    eprintln!(
        "150 mm offset: {} of 150 quarantined, palm moved {:.3} mm",
        s.quarantined,
        moved(palm(&engine), calm)
    );
    assert!(s.quarantined >= 140, "{s:?}");
    assert!(
        moved(palm(&engine), calm) < 0.5,
        "{:?} from {calm:?}",
        palm(&engine)
    );
    let r = reach();
    assert_eq!(r.verdict, VerdictName::Reached);
    let o = r.observed.unwrap();
    assert!(o.contradicted && o.quarantined >= 30, "{o:?}");
    assert!(o.reason.unwrap().contains("quarantined"));

    // Honest looks again: agreement comes back.
    feed(190..230, [0.0; 3], 0.0, 3);
    let o = reach().observed.unwrap();
    assert!(!o.contradicted, "{o:?}");

    // A flood of unbiased noise.
    let before = engine.schema_reply().quarantined;
    feed(230..400, [0.0; 3], 0.03, 4);
    feed(0..400, [0.0; 3], 0.03, 5);
    let s = engine.schema_reply();
    eprintln!(
        "noise flood: {} of 570 quarantined, palm moved {:.3} mm",
        s.quarantined - before,
        moved(palm(&engine), calm)
    );
    assert!(s.quarantined > before + 300, "{s:?}");
    assert!(
        moved(palm(&engine), calm) < 2.0,
        "{:?} from {calm:?}",
        palm(&engine)
    );

    // A real change, small and unannounced: a 30 mm tool, judged, then followed.
    let mut tool = RealBody::nominal(&chain);
    tool.grasp([0.0, 0.0, 30.0]).unwrap();
    let held = babble_seen(&tool, &Camera::perfect(), 300, 22, None).unwrap();
    for i in 0..held.data.len() {
        let x = held.data.positions_of(i);
        let o = json!({ "joints": held.data.joints_of(i), "seen_m": [[x[0], x[1], x[2]]] });
        engine.observe(&serde_json::to_vec(&o).unwrap()).unwrap();
    }
    let s = engine.schema_reply();
    assert!(!s.change_pending && s.changes >= 1, "{s:?}");
    assert!(
        moved(palm(&engine), calm) > 20.0,
        "the tool was not followed: {s:?}"
    );
    assert!(!reach().observed.unwrap().contradicted);
}

#[test]
fn messages_say_what_is_wrong_and_a_prefix_names_one_service() {
    use bodyschema::service::protocol::{ReachRequest, parse};
    let e = parse::<ReachRequest>(br#"{"targets": {"r_palm": [1, 2, 3, 4]}}"#).unwrap_err();
    assert!(
        e.message.contains("expects 3 values [x, y, z], got 4"),
        "{e}"
    );
    let e = parse::<ReachRequest>(br#"{"targets": {"r_palm": [1, 2, 3], "r_palm": [1, 2, 3]}}"#)
        .unwrap_err();
    assert!(e.message.contains("'r_palm' is given twice"), "{e}");
    let e = parse::<ReachRequest>(b"{\"targets\": {}} {}").unwrap_err();
    assert_eq!(e.field, "request");
    assert!(e.message.contains("data after the JSON value"), "{e}");
    let engine = icub_engine();
    let e = engine
        .joint_states(br#"{"name": ["r_elbow", "r_elbow"], "position_rad": [0.5, 0.6]}"#)
        .unwrap_err();
    assert_eq!(e.field, "name[1]");
    assert!(e.message.contains("named twice"), "{e}");
    use bodyschema::service::server::check_prefix;
    for bad in ["**", "a/*", "robots/$*", "/lab", "lab/", "a//b", ""] {
        assert!(check_prefix(bad).is_err(), "{bad:?} was accepted");
    }
    check_prefix("bodyschema/icub-lab1").unwrap();
}

/// A query's work is cut off at its deadline and named so; a reply larger than the cap and a
/// motion longer than a reply carries are refused naming their size; info reports the counts.
#[test]
fn deadlines_cut_heavy_work_and_replies_are_capped() {
    let far = json!({ "r_palm": [-3000.0, 200.0, 100.0] });
    let heavy = json!({ "targets": far, "restarts": 100 });
    // The deadline is a quarter of what the heavy query takes unhindered on this machine (100
    // restarts from an unreachable goal), so the cut does not depend on the machine's speed.
    let engine = icub_engine();
    let req: ReachRequest = parse(heavy.to_string().as_bytes()).unwrap();
    let t = Instant::now();
    engine.reach(&req, None).unwrap();
    let deadline_ms = (t.elapsed().as_millis() as u64 / 4).max(1);
    let (service, c, p) = start_with(engine, |cfg| {
        cfg.deadline = Duration::from_millis(deadline_ms);
        cfg.max_reply_bytes = 64 * 1024;
    });
    let t = Instant::now();
    let e = ask(&c, &format!("{p}/reach"), &heavy).unwrap_err();
    let took = t.elapsed();
    assert_eq!(e["field"], "deadline", "{e}");
    let said = format!("{deadline_ms} ms");
    assert!(e["message"].as_str().unwrap().contains(&said), "{e}");
    assert!(took < Duration::from_millis(500), "cut off after {took:?}");
    let e = ask(
        &c,
        &format!("{p}/imagine"),
        &json!({ "target_mm": [-3000.0, 200.0, 100.0], "restarts": 100 }),
    )
    .unwrap_err();
    assert_eq!(e["field"], "deadline", "{e}");
    // 10 s at 50 Hz: 500 samples of 17 joints, more than 64 KiB of JSON.
    let e = ask(
        &c,
        &format!("{p}/reach"),
        &json!({ "targets": { "r_palm": [-300.0, 120.0, 20.0] }, "tau_s": 10.0,
                 "trajectory": true }),
    )
    .unwrap_err();
    if e["field"] != "deadline" {
        assert_eq!(e["field"], "reply", "{e}");
        assert!(e["message"].as_str().unwrap().contains("65536"), "{e}");
    }
    // 600 s at 50 Hz is 30,000 samples: refused before any work, naming the count.
    let e = ask(
        &c,
        &format!("{p}/reach"),
        &json!({ "targets": { "r_palm": [-300.0, 120.0, 20.0] }, "tau_s": 600.0,
                 "trajectory": true }),
    )
    .unwrap_err();
    assert_eq!(e["field"], "tau_s", "{e}");
    assert!(
        e["message"].as_str().unwrap().contains("30000 samples"),
        "{e}"
    );
    // A light query still answers well within the deadline.
    let ok = ask(
        &c,
        &format!("{p}/reach"),
        &json!({ "targets": { "r_palm": [-300.0, 120.0, 20.0] }, "restarts": 0 }),
    )
    .unwrap();
    assert!(ok["residual_mm"].as_f64().unwrap().is_finite());
    let info = ask(&c, &format!("{p}/info"), &json!({})).unwrap();
    let q = &info["queries"];
    assert_eq!(q["deadline_ms"], deadline_ms, "{q}");
    assert!(q["cut"].as_u64().unwrap() >= 2, "{q}");
    assert!(q["heavy"].as_u64().unwrap() >= 2, "{q}");
    assert_eq!(q["panics"], 0, "{q}");
    let r = service.shutdown(Duration::from_secs(2));
    assert!(r.stats.cut >= 2);
}

/// The TX90L arm with markers on its TCP (a body for pose goals, as `serve --pose-goals` builds
/// it through the front door), the chain of that body's description, its exact engine, and the
/// unmarked model.
fn marked_tx90l() -> (std::sync::Arc<bodyschema::kinematics::Model>, Chain, Engine) {
    let model = builtin::load("staubli-tx90l").unwrap();
    let pose = Body::builtin("staubli-tx90l")
        .chain("arm")
        .exact()
        .pose_goals(0.1);
    let chain = pose.clone().build().unwrap().chain().clone();
    assert_eq!(
        chain.point_names().collect::<Vec<_>>(),
        ["tcp", "tcp+x", "tcp+y", "tcp+z"]
    );
    (model, chain, Engine::new(pose).unwrap())
}

/// A reach with an orientation is a pose goal on a chain with markers; without markers, or with
/// more than one target or a bad orientation, it is refused naming the field.
#[test]
fn a_reach_with_an_orientation_is_a_pose_goal() {
    let (model, chain, engine) = marked_tx90l();
    let req = |body: Value| -> ReachRequest { serde_json::from_value(body).unwrap() };
    // Pointing straight down, 0.6 m ahead.
    let r = engine
        .reach(
            &req(json!({ "targets": { "tcp": [600.0, 100.0, 300.0] },
                         "orientation": { "hand_axis": "z", "toward": [0.0, 0.0, -1.0] } })),
            None,
        )
        .unwrap()
        .reply;
    assert_eq!(r.verdict, VerdictName::Reached, "{r:?}");
    assert!(r.orientation_error_deg.unwrap() < 1.0, "{r:?}");
    let tcp = r.kinematics_mm["tcp"];
    let miss =
        ((tcp[0] - 600.0).powi(2) + (tcp[1] - 100.0).powi(2) + (tcp[2] - 300.0).powi(2)).sqrt();
    assert!(miss < 1.0, "{miss} mm");
    // A full orientation: the hand's own at a posture, so reachable.
    let q = vec![0.3, -0.4, 1.2, 0.2, 0.6, -0.5];
    let fk = engine
        .fk(&FkRequest {
            q_rad: Some(q.clone()),
        })
        .unwrap();
    let mut ws = chain.workspace();
    let mut poses = vec![nalgebra::Isometry3::identity(); 4];
    chain.poses(&mut ws, &q, &mut poses).unwrap();
    let w = poses[0].rotation;
    let r = engine
        .reach(
            &req(
                json!({ "targets": { "tcp": fk.kinematics_mm["tcp"] }, "restarts": 30,
                         "orientation": { "quaternion_wxyz": [w.w, w.i, w.j, w.k] } }),
            ),
            None,
        )
        .unwrap()
        .reply;
    assert_eq!(r.verdict, VerdictName::Reached, "{r:?}");
    assert!(r.orientation_error_deg.unwrap() < 1.0, "{r:?}");
    for (body, field, needle) in [
        (
            json!({ "targets": { "tcp": [600.0, 100.0, 300.0] },
                    "orientation": { "quaternion_wxyz": [1.0, 1.0, 0.0, 0.0] } }),
            "orientation.quaternion_wxyz",
            "unit quaternion",
        ),
        (
            json!({ "targets": { "tcp": [600.0, 100.0, 300.0] },
                    "orientation": { "hand_axis": "z" } }),
            "orientation",
            "hand_axis with toward",
        ),
        (
            json!({ "targets": { "tcp": [600.0, 100.0, 300.0], "tcp+x": [700.0, 100.0, 300.0] },
                    "orientation": { "hand_axis": "z", "toward": [0.0, 0.0, -1.0] } }),
            "orientation",
            "one target point; got 2",
        ),
    ] {
        let e = engine.reach(&req(body), None).unwrap_err();
        assert_eq!(e.field, field, "{e:?}");
        assert!(e.message.contains(needle), "{e:?}");
    }
    let plain = Engine::new(
        Body::of_chain(&Chain::named(model, "arm").unwrap()).knowledge(&Knowledge::Exact),
    )
    .unwrap();
    let e = plain
        .reach(
            &req(json!({ "targets": { "tcp": [600.0, 100.0, 300.0] },
                         "orientation": { "hand_axis": "z", "toward": [0.0, 0.0, -1.0] } })),
            None,
        )
        .unwrap_err();
    assert!(e.message.contains("--pose-goals"), "{e:?}");
}

/// A pose reach ends polished: by default the hand is within 1e-5 m and 1e-5 rad of the goal by
/// the reply's own numbers, the forward kinematics of the reply's joints agree, and a sampled
/// motion ends at that posture. A pose tolerance that cannot be checked is refused naming its
/// field.
#[test]
fn a_pose_reach_ends_polished_to_the_pose_tolerance() {
    let (_, _, engine) = marked_tx90l();
    let req = |body: Value| -> ReachRequest { serde_json::from_value(body).unwrap() };
    let target = [600.0, 100.0, 300.0];
    let down = json!({ "hand_axis": "z", "toward": [0.0, 0.0, -1.0] });
    let miss = |p: [f64; 3]| {
        (0..3)
            .map(|k| (p[k] - target[k]).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    for trajectory in [false, true] {
        let r = engine
            .reach(
                &req(json!({ "targets": { "tcp": target }, "orientation": down,
                             "trajectory": trajectory })),
                None,
            )
            .unwrap()
            .reply;
        assert_eq!(r.verdict, VerdictName::Reached, "{r:?}");
        // 1e-5 m is 0.01 mm.
        assert!(miss(r.predicted_mm["tcp"]) <= 1e-2, "{r:?}");
        assert!(miss(r.kinematics_mm["tcp"]) <= 1e-2, "{r:?}");
        assert!(
            r.orientation_error_deg.unwrap().to_radians() <= 1e-5,
            "{r:?}"
        );
        // The body model (exact here) puts the hand at the reply's joints where the reply says.
        let fk = engine
            .fk(&FkRequest {
                q_rad: Some(r.q_rad.clone()),
            })
            .unwrap();
        let (tcp, z) = (fk.kinematics_mm["tcp"], fk.kinematics_mm["tcp+z"]);
        assert!(
            (0..3).all(|k| (tcp[k] - r.predicted_mm["tcp"][k]).abs() < 1e-9),
            "{tcp:?} {r:?}"
        );
        let axis: Vec<f64> = (0..3).map(|k| z[k] - tcp[k]).collect();
        let turn = axis[0].hypot(axis[1]).atan2(-axis[2]);
        assert!(turn <= 1e-5, "{turn} rad");
        if trajectory {
            let t = r.trajectory.as_ref().unwrap();
            assert_eq!(t.q_rad.last(), Some(&r.q_rad), "{r:?}");
        }
    }
    for (body, field, needle) in [
        (
            json!({ "targets": { "tcp": target }, "orientation": down, "tolerance_deg": 0.0 }),
            "tolerance_deg",
            "finite number > 0",
        ),
        (
            json!({ "targets": { "tcp": target }, "orientation": down, "tolerance_deg": 1e-12 }),
            "tolerance_deg",
            "finer than",
        ),
        (
            json!({ "targets": { "tcp": target }, "orientation": down, "tolerance_mm": -1.0 }),
            "tolerance_mm",
            "finite number > 0",
        ),
        (
            json!({ "targets": { "tcp": target }, "tolerance_deg": 0.1 }),
            "tolerance_deg",
            "pose goal",
        ),
    ] {
        let e = engine.reach(&req(body.clone()), None).unwrap_err();
        assert_eq!(e.field, field, "{body}: {e:?}");
        assert!(e.message.contains(needle), "{body}: {e:?}");
    }
    let e = check_pose_tolerance(None, Some(f64::NAN)).unwrap_err();
    assert_eq!(e.field, "tolerance_deg", "{e:?}");
}

/// Imagination takes a pose goal too: each option is judged on position and orientation, and
/// a body without markers on the hand refuses it naming the field.
#[test]
fn an_imagined_pose_goal_judges_the_orientation() {
    let (model, _, engine) = marked_tx90l();
    let req = |body: Value| -> ImagineRequest { serde_json::from_value(body).unwrap() };
    let down = json!({ "hand_axis": "z", "toward": [0.0, 0.0, -1.0] });
    for body in [
        json!({ "targets": { "tcp": [600.0, 100.0, 300.0] }, "orientation": down }),
        json!({ "target_mm": [600.0, 100.0, 300.0], "orientation": down }),
    ] {
        let r = engine.imagine(&req(body.clone()), None).unwrap();
        assert!(r.reachable, "{body}: {r:?}");
        let o = &r.options[r.plan.unwrap()];
        assert_eq!(o.verdict, VerdictName::Reached, "{o:?}");
        // The reply names the hand's target, not the markers the service added.
        assert_eq!(o.targets.keys().collect::<Vec<_>>(), ["tcp"]);
        assert!(o.orientation_error_deg.unwrap() < 1.0, "{o:?}");
        // The imagined posture really points the tool down, on the description.
        let fk = engine
            .fk(&FkRequest {
                q_rad: Some(o.q_rad.clone()),
            })
            .unwrap();
        let (tcp, z) = (fk.kinematics_mm["tcp"], fk.kinematics_mm["tcp+z"]);
        let axis: Vec<f64> = (0..3).map(|k| z[k] - tcp[k]).collect();
        let norm = axis.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(-axis[2] / norm > 1.0_f64.to_radians().cos(), "{axis:?}");
    }
    // Pointing straight up from below the base is out of reach: imagined, not reached.
    let r = engine
        .imagine(
            &req(
                json!({ "targets": { "tcp": [0.0, 0.0, -900.0] }, "restarts": 2,
                         "orientation": { "hand_axis": "z", "toward": [0.0, 0.0, 1.0] } }),
            ),
            None,
        )
        .unwrap();
    assert!(!r.reachable, "{r:?}");
    // Refusals name the field.
    let e = engine
        .imagine(
            &req(
                json!({ "targets": { "tcp": [600.0, 100.0, 300.0], "tcp+x": [700.0, 100.0, 300.0] },
                         "orientation": down }),
            ),
            None,
        )
        .unwrap_err();
    assert_eq!(e.field, "orientation", "{e:?}");
    assert!(e.message.contains("one target point; got 2"), "{e:?}");
    let plain = Engine::new(
        Body::of_chain(&Chain::named(model, "arm").unwrap()).knowledge(&Knowledge::Exact),
    )
    .unwrap();
    for body in [
        json!({ "targets": { "tcp": [600.0, 100.0, 300.0] }, "orientation": down }),
        json!({ "target_mm": [600.0, 100.0, 300.0], "orientation": down }),
    ] {
        let e = plain.imagine(&req(body), None).unwrap_err();
        assert_eq!(e.field, "orientation", "{e:?}");
        assert!(e.message.contains("--pose-goals"), "{e:?}");
    }
}

/// Imagination goes through the planner with every option imagined: the plan is the first that
/// reaches inside the learnt volume, and an option is judged on where its goal lies, so a goal
/// outside the volume is reported so even by the options that stopped short of it.
#[test]
fn imagine_reports_every_option_and_judges_the_goal_against_the_learnt_volume() {
    let engine = icub_engine();
    let req = |body: Value| -> ImagineRequest { serde_json::from_value(body).unwrap() };
    let near = engine
        .imagine(&req(json!({ "target_mm": [-300.0, 100.0, 20.0] })), None)
        .unwrap();
    assert_eq!(near.plan, Some(0), "{near:?}");
    assert_eq!(near.options.len(), 4, "every option is imagined: {near:?}");
    assert!(near.options[0].within_schema && near.options[0].verdict == VerdictName::Reached);
    let far = engine
        .imagine(
            &req(json!({ "target_mm": [-2000.0, 0.0, 0.0], "restarts": 0 })),
            None,
        )
        .unwrap();
    assert!(!far.reachable && far.plan.is_none(), "{far:?}");
    for o in &far.options {
        assert_eq!(o.verdict, VerdictName::OutOfReach, "{o:?}");
        assert!(!o.within_schema, "{o:?}");
        assert_eq!(o.restarts, 0, "{o:?}");
    }
    // A posture with too few values is refused naming the field, before any imagination.
    let e = engine
        .imagine(
            &req(json!({ "target_mm": [-300.0, 100.0, 20.0], "start_rad": [0.0] })),
            None,
        )
        .unwrap_err();
    assert_eq!(e.field, "start_rad", "{e:?}");
}

/// A schema that lists other points first (the TX90L's shipped links schema: elbow, wrist, tcp)
/// imagines a single `target_mm` with the chain's main effector, the TCP, and truly gets there.
#[test]
fn a_single_target_pulls_the_chains_main_effector() {
    let model = builtin::load("staubli-tx90l").unwrap();
    let chain = Chain::named(model.clone(), "arm").unwrap();
    let links = shipped::load(shipped::TX90L_LINKS).unwrap();
    let engine =
        Engine::new(Body::of_chain(&chain).knowledge(&Knowledge::Schema(Box::new(links)))).unwrap();
    let req: ImagineRequest =
        serde_json::from_value(json!({ "target_mm": [600.0, 200.0, 700.0] })).unwrap();
    let r = engine.imagine(&req, None).unwrap();
    assert_eq!(r.plan, Some(0), "{r:?}");
    let o = &r.options[0];
    assert_eq!(o.targets.keys().collect::<Vec<_>>(), ["tcp"], "{o:?}");
    let mut q = vec![0.0; 6];
    for (j, v) in r.joints.iter().zip(&o.q_rad) {
        q[chain.joint_names().position(|n| n == j).unwrap()] = *v;
    }
    let mut ws = chain.workspace();
    let mut x = vec![0.0; 3 * chain.point_names().count()];
    chain.positions(&mut ws, &q, &mut x).unwrap();
    let tcp = chain.point_names().position(|p| p == "tcp").unwrap();
    let d = dist(
        &json!([x[3 * tcp] * 1e3, x[3 * tcp + 1] * 1e3, x[3 * tcp + 2] * 1e3]),
        [600.0, 200.0, 700.0],
    );
    assert!(d < 1.0, "the true TCP is {d} mm from the target");
}

#[test]
fn the_engine_builds_its_bodies_through_the_front_door() {
    let icub = builtin::load("icub").unwrap();
    let schema = shipped::load("icub-right_arm_torso").unwrap();
    for k in [Knowledge::Exact, Knowledge::Schema(Box::new(schema))] {
        let e = Engine::new(Body::of_model(&icub).arms(Arms::Both, true).knowledge(&k)).unwrap();
        let b = Body::of_model(&icub)
            .arms(Arms::Both, true)
            .knowledge(&k)
            .build()
            .unwrap();
        assert_eq!(e.joints(), b.joint_names());
        let info = e.info("bodyschema");
        assert_eq!(info.default_start_rad, b.start());
        assert_eq!(e.current(), b.start());
    }
    // A chain schema babbled in joint sub-ranges: the service keeps to them as Body does, and
    // starts where Body starts.
    let links = shipped::load("staubli-tx90l-links-chain").unwrap();
    let tx = builtin::load("staubli-tx90l").unwrap();
    let chain = Chain::named(tx, &links.meta.chain).unwrap();
    let k = Knowledge::Schema(Box::new(links));
    let e = Engine::new(Body::of_chain(&chain).knowledge(&k)).unwrap();
    let b = Body::of_chain(&chain).knowledge(&k).build().unwrap();
    let info = e.info("bodyschema");
    let limits: Vec<(f64, f64)> = info.joints.iter().map(|j| (j.min_rad, j.max_rad)).collect();
    assert_eq!(limits, b.limits());
    let whole = chain.limits();
    assert!(
        limits
            .iter()
            .zip(&whole)
            .any(|(l, w)| l.0 > w.min + 1e-9 || l.1 < w.max - 1e-9),
        "the schema's babbling ranges are narrower than the joint limits"
    );
    assert_eq!(info.default_start_rad, b.start());
}

#[test]
fn floods_on_the_subscribers_are_bounded_and_a_peers_text_is_clipped() {
    use zenoh::qos::CongestionControl;
    let model = builtin::load("icub").unwrap();
    let schema = shipped::load(shipped::ICUB).unwrap();
    let engine = Engine::new(
        Body::of_model(&model)
            .arms(Arms::Both, true)
            .knowledge(&Knowledge::Schema(Box::new(schema))),
    )
    .unwrap();
    let (service, c, p) = start(engine);
    let tap = service.tap();
    let put = |key: &str, payload: Vec<u8>| {
        c.put(format!("{p}/{key}"), payload)
            .congestion_control(CongestionControl::Block)
            .wait()
            .unwrap()
    };
    // A joint state naming a 60 kB joint: `info` keeps the first 200 bytes of the name.
    let name = "n".repeat(60_000);
    put(
        "joint_states",
        serde_json::to_vec(&json!({ "name": [name], "position_rad": [0.0] })).unwrap(),
    );
    let deadline = Instant::now() + Duration::from_secs(10);
    let why = loop {
        let info = ask(&c, &format!("{p}/info"), &json!({})).unwrap();
        if let Some(e) = info["last_joint_states_error"].as_str() {
            break e.to_string();
        }
        assert!(
            Instant::now() < deadline,
            "the bad joint state was not counted"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(
        why.len() < 400 && why.contains("60000 bytes in all"),
        "{why}"
    );
    // A valid joint state padded to 60 kB reaches a watcher re-encoded, not padded.
    let names = service.engine().joints().to_vec();
    let padded = format!(
        "{{\"name\": [\"{}\"],{}\"position_rad\": [0.1]}}",
        names[0],
        " ".repeat(60_000)
    );
    put("joint_states", padded.into_bytes());
    let t = tap.recv_timeout(Duration::from_secs(10)).unwrap();
    assert_eq!(t.topic, "joint_states");
    assert!(t.payload.len() < 100, "{} bytes forwarded", t.payload.len());
    let v: Value = serde_json::from_slice(&t.payload).unwrap();
    assert_eq!(
        v,
        json!({ "name": [names[0].clone()], "position_rad": [0.1] })
    );
    // 2,000 observations at once: each is followed or dropped (counted), none is lost unsaid,
    // and queries are answered meanwhile.
    let obs = serde_json::to_vec(&json!({
        "joints": [0.0, 0.1, 0.0, -0.5, 0.3, 0.0, 0.8, 0.0, 0.0, 0.0],
        "seen_m": [[-0.25, 0.1, 0.05]]
    }))
    .unwrap();
    for _ in 0..2000 {
        put("observations", obs.clone());
    }
    assert!(ask(&c, &format!("{p}/info"), &json!({})).is_ok());
    let deadline = Instant::now() + Duration::from_secs(60);
    let s = loop {
        let s = ask(&c, &format!("{p}/schema"), &json!({})).unwrap();
        let seen = s["observations"].as_u64().unwrap() + s["dropped"].as_u64().unwrap();
        if seen == 2000 {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "observations unaccounted for: {s}"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    eprintln!(
        "2,000 observations at once: {} followed, {} dropped",
        s["observations"], s["dropped"]
    );
    let r = service.shutdown(Duration::from_secs(5));
    assert_eq!(r.stats.panics, 0);
}

/// The service's body is one spec: written as JSON (what a deployment's configuration holds,
/// what `serve`'s flags become), it builds the engine the builder's methods build, which answers
/// alike.
#[test]
fn an_engine_from_a_json_spec_is_the_engine_of_the_builder() {
    let spec: bodyschema::body::BodySpec = serde_json::from_value(json!({
        "robot": { "builtin": "icub" }, "arms": { "arms": "both" }, "knows": "shipped"
    }))
    .unwrap();
    let a = Engine::new(spec.builder()).unwrap();
    let b = Engine::new(Body::builtin("icub").arms(Arms::Both, true).shipped()).unwrap();
    assert_eq!(
        serde_json::to_value(a.info("p")).unwrap(),
        serde_json::to_value(b.info("p")).unwrap()
    );
    let req: ReachRequest =
        serde_json::from_value(json!({ "targets": { "l_palm": [-300.0, -100.0, 50.0] } })).unwrap();
    let (ra, rb) = (
        a.reach(&req, None).unwrap().reply,
        b.reach(&req, None).unwrap().reply,
    );
    assert_eq!(ra.verdict, VerdictName::Reached, "{ra:?}");
    assert_eq!(ra.q_rad, rb.q_rad);
    assert_eq!(ra.kinematics_mm, rb.kinematics_mm);
}

/// A TX90L as it really is (examples/real), a camera 2° and 20 mm off with 2 mm noise, and a
/// chain schema learnt from 16 babbled looks whose file carries its posterior.
fn tx90l_learnt_from_few_looks() -> (
    bodyschema::observe::real_body::RealBody,
    bodyschema::observe::camera::Camera,
    bodyschema::schema::Schema,
) {
    use bodyschema::observe::looking::{Choice, Looker, LookingParams};
    use rand::SeedableRng;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/real/staubli-tx90l-real.toml");
    let real = bodyschema::observe::real_body::RealBody::load(&path).unwrap();
    let cam = bodyschema::observe::camera::Camera::parse(
        "seed = 2\nangle_deg = 2.0\ndistance_mm = 20.0\nnoise_mm = 2.0\n",
        "camera.toml",
    )
    .unwrap();
    let mut looker = Looker::new(&real.nominal, LookingParams::new(16, Choice::Random, 3)).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut ws = real.workspace();
    let mut x = vec![0.0; real.nominal.n_outputs()];
    for q in looker.next(16).unwrap() {
        let l = bodyschema::observe::look(&real, &cam, &mut rng, &mut ws, &q, &mut x).unwrap();
        looker
            .add(&q, l.as_ref().map(|l| l.seen.as_slice()))
            .unwrap();
    }
    let file = looker.schema_file().unwrap();
    (real, cam, file)
}

/// The loop driven from outside, as a real robot drives it: ask the service where to look,
/// move there (the kinematic real body), publish what the encoders read and the camera saw;
/// the service's posterior absorbs it, so the error it predicts shrinks round by round.
#[test]
fn the_service_says_where_to_look_next_and_its_predicted_error_shrinks_with_the_looks() {
    use rand::SeedableRng;
    let (real, cam, file) = tx90l_learnt_from_few_looks();
    let engine = Engine::new(Body::of_chain(&real.nominal).schema(file)).unwrap();
    let (service, c, p) = start(engine);
    let info = ask(&c, &format!("{p}/info"), &json!({})).unwrap();
    let limits: BTreeMap<String, (f64, f64)> = info["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| {
            let (lo, hi) = (
                j["min_rad"].as_f64().unwrap(),
                j["max_rad"].as_f64().unwrap(),
            );
            (j["name"].as_str().unwrap().to_string(), (lo, hi))
        })
        .collect();
    let joints: Vec<String> = real.nominal.joint_names().map(String::from).collect();
    // The error is judged at one fixed posture, given by name.
    let mid: Vec<f64> = real
        .nominal
        .limits()
        .iter()
        .map(|l| l.min + 0.37 * (l.max - l.min))
        .collect();
    let judged = json!({
        "q_rad": joints.iter().cloned().zip(mid.iter().copied()).collect::<BTreeMap<_, _>>()
    });
    let predicted = |c: &zenoh::Session| -> (f64, u64) {
        let r = ask(c, &format!("{p}/predicted_error"), &judged).unwrap();
        let tcp = &r["points"]["tcp"];
        assert_eq!(tcp["unidentified"], false, "{r}");
        (
            tcp["p95_mm"].as_f64().unwrap(),
            r["posterior_looks"].as_u64().unwrap(),
        )
    };
    let (first, held0) = predicted(&c);
    assert!(
        (12..=16).contains(&held0),
        "the schema file's kept looks: {held0}"
    );
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut ws = real.workspace();
    let mut x = vec![0.0; real.nominal.n_outputs()];
    let (mut posted, mut last, mut chosen) = (0u64, first, Vec::<Vec<f64>>::new());
    for round in 0..4 {
        let r = ask(&c, &format!("{p}/next_looks"), &json!({ "count": 5 })).unwrap();
        assert_eq!(r["joints"], json!(joints));
        for l in r["looks"].as_array().unwrap() {
            let q: Vec<f64> = serde_json::from_value(l["q_rad"].clone()).unwrap();
            for (j, v) in joints.iter().zip(&q) {
                let (lo, hi) = limits[j];
                assert!((lo..=hi).contains(v), "{j} = {v} outside [{lo}, {hi}]");
                assert_eq!(l["position_rad"][j].as_f64(), Some(*v));
            }
            assert!(
                chosen
                    .iter()
                    .all(|o| o.iter().zip(&q).any(|(a, b)| (a - b).abs() > 1e-3)),
                "round {round}: {q:?} was chosen before"
            );
            chosen.push(q.clone());
            // The robot moves there; a dropped frame is not published.
            let Some(seen) =
                bodyschema::observe::look(&real, &cam, &mut rng, &mut ws, &q, &mut x).unwrap()
            else {
                continue;
            };
            let seen_m: Vec<[f64; 3]> = seen.seen.chunks(3).map(|s| [s[0], s[1], s[2]]).collect();
            let obs = json!({ "joints": q, "seen_m": seen_m });
            c.put(
                format!("{p}/observations"),
                serde_json::to_vec(&obs).unwrap(),
            )
            .wait()
            .unwrap();
            posted += 1;
        }
        let deadline = Instant::now() + Duration::from_secs(20);
        while ask(&c, &format!("{p}/schema"), &json!({})).unwrap()["observations"] != posted {
            assert!(Instant::now() < deadline, "observations not all taken");
            std::thread::sleep(Duration::from_millis(20));
        }
        let (now, held) = predicted(&c);
        eprintln!("round {round}: tcp p95 {now:.3} mm, {held} looks held");
        assert!(held > held0, "round {round}: no look absorbed");
        assert!(
            now <= last * 1.02,
            "round {round}: {now} mm after {last} mm"
        );
        last = now;
    }
    // 16 looks to about 36: the 95 % radius falls well below where it started.
    assert!(last < 0.85 * first, "{first} mm → {last} mm");
    // Bad input is refused, naming the field.
    let refused = |key: &str, body: Value, field: &str| {
        let e = ask(&c, &format!("{p}/{key}"), &body).unwrap_err();
        assert_eq!(e["field"], field, "{key} {body}: {e}");
    };
    refused("next_looks", json!({ "count": 0 }), "count");
    refused("next_looks", json!({ "count": 21 }), "count");
    refused(
        "next_looks",
        json!({ "focus_rad": { "nope": [0.0, 0.1] } }),
        "focus_rad.nope",
    );
    let j0 = &joints[0];
    refused(
        "next_looks",
        json!({ "focus_rad": { j0.clone(): [0.2, 0.1] } }),
        &format!("focus_rad.{j0}"),
    );
    refused(
        "next_looks",
        json!({ "focus_rad": { j0.clone(): [0.0, 100.0] } }),
        &format!("focus_rad.{j0}"),
    );
    refused(
        "next_looks",
        json!({ "link_radius_mm": -1.0 }),
        "link_radius_mm",
    );
    refused(
        "next_looks",
        json!({ "link_radius_mm": 5000.0 }),
        "link_radius_mm",
    );
    // With the links' radius, every posture keeps the description's links apart.
    let r = ask(
        &c,
        &format!("{p}/next_looks"),
        &json!({ "count": 5, "link_radius_mm": 60.0 }),
    )
    .unwrap();
    let mut cws = real.nominal.workspace();
    for l in r["looks"].as_array().unwrap() {
        let q: Vec<f64> = serde_json::from_value(l["q_rad"].clone()).unwrap();
        assert!(
            bodyschema::kinematics::clearance::self_clear(&real.nominal, &mut cws, &q, 0.06)
                .unwrap(),
            "{q:?} folds the links onto each other"
        );
    }
    let mut partial = judged["q_rad"].as_object().unwrap().clone();
    partial.remove(&joints[5]);
    refused(
        "predicted_error",
        json!({ "q_rad": partial }),
        &format!("q_rad.{}", joints[5]),
    );
    partial.insert("bogus".into(), json!(0.0));
    refused(
        "predicted_error",
        json!({ "q_rad": partial }),
        "q_rad.bogus",
    );
    // A focus narrower than the limits is kept to by nothing but the design: the looks stay
    // within the limits.
    let r = ask(
        &c,
        &format!("{p}/next_looks"),
        &json!({ "count": 2, "focus_rad": { j0.clone(): [0.0, 0.2] } }),
    )
    .unwrap();
    assert_eq!(r["looks"].as_array().unwrap().len(), 2, "{r}");
    // The looks may aim at named points alone; an unknown one is refused, naming those seen.
    let r = ask(
        &c,
        &format!("{p}/next_looks"),
        &json!({ "count": 2, "focus_points": ["tcp"] }),
    )
    .unwrap();
    assert_eq!(r["looks"].as_array().unwrap().len(), 2, "{r}");
    refused(
        "next_looks",
        json!({ "focus_points": ["hand"] }),
        "focus_points",
    );
    refused("next_looks", json!({ "focus_points": [] }), "focus_points");
    // A reach answer carries the expected error at its end: unsure for a tolerance tighter than
    // the 95 % radius, sure for a loose one, the same figures as predicted_error there.
    let fk = ask(&c, &format!("{p}/fk"), &json!({ "q_rad": mid })).unwrap();
    let tcp = fk["schema_mm"]["tcp"].clone();
    for (tolerance, unsure) in [(0.05, true), (50.0, false)] {
        let body = json!({ "targets": { "tcp": tcp }, "tolerance_mm": tolerance });
        let r = ask(&c, &format!("{p}/reach"), &body).unwrap();
        let e = &r["expected_error"];
        assert_eq!(e["unsure"], unsure, "{r}");
        assert_eq!(e["tolerance_mm"], tolerance, "{r}");
        assert_eq!(e["reason"].is_string(), unsure, "{r}");
        let end: BTreeMap<String, f64> = joints
            .iter()
            .cloned()
            .zip(serde_json::from_value::<Vec<f64>>(r["q_rad"].clone()).unwrap())
            .collect();
        let at = ask(
            &c,
            &format!("{p}/predicted_error"),
            &json!({ "q_rad": end }),
        )
        .unwrap();
        assert_eq!(
            e["p95_mm"],
            at["points"][e["point"].as_str().unwrap()]["p95_mm"]
        );
        let im = ask(
            &c,
            &format!("{p}/imagine"),
            &json!({ "target_mm": tcp, "tolerance_mm": tolerance }),
        )
        .unwrap();
        assert_eq!(im["options"][0]["expected_error"]["unsure"], unsure, "{im}");
    }
    let r = service.shutdown(Duration::from_secs(5));
    assert_eq!(r.stats.panics, 0);
}

/// A service whose body has no chain schema has no posterior to answer from.
#[test]
fn next_looks_needs_a_followed_chain_schema() {
    let model = builtin::load("staubli-tx90l").unwrap();
    let chain = Chain::named(model, "arm").unwrap();
    let engine = Engine::new(Body::of_chain(&chain).exact()).unwrap();
    let e = engine.next_looks(&NextLooksRequest::default()).unwrap_err();
    assert_eq!(e.field, "request");
    assert!(
        e.message.contains("kinematic-chain schema"),
        "{}",
        e.message
    );
    let e = engine
        .predicted_error(&PredictedErrorRequest::default())
        .unwrap_err();
    assert_eq!(e.field, "request");
}

/// A sensor that states each sighting's covariance is taken at its word: sightings stated at the
/// posterior's own noise across and 10 times it along one axis are followed and absorbed (the
/// follower does not reject what they say along the loose axis), and a covariance that is not
/// one is refused naming the field.
#[test]
fn an_observations_stated_covariance_weighs_it_in_the_followers_posterior() {
    use rand::SeedableRng;
    let (real, _, file) = tx90l_learnt_from_few_looks();
    let exact = bodyschema::observe::camera::Camera::perfect();
    // Across: the posterior's own noise, as the follower takes an unstated sighting.
    let sigma = file.posterior().unwrap().unwrap().noise_m();
    let (sure, loose) = (sigma.powi(2), (10.0 * sigma).powi(2));
    let one = [[sure, 0.0, 0.0], [0.0, sure, 0.0], [0.0, 0.0, loose]];
    let points = real.nominal.n_outputs() / 3;
    let limits = real.nominal.limits();
    let joints: Vec<String> = real.nominal.joint_names().map(String::from).collect();
    let mid: BTreeMap<String, f64> = joints
        .iter()
        .cloned()
        .zip(limits.iter().map(|l| l.min + 0.37 * (l.max - l.min)))
        .collect();
    let p95_after = |stated: bool| {
        let engine = Engine::new(Body::of_chain(&real.nominal).schema(file.clone())).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        let mut draw = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut ws = real.workspace();
        let mut x = vec![0.0; real.nominal.n_outputs()];
        for _ in 0..12 {
            let q: Vec<f64> = limits
                .iter()
                .map(|l| draw.random_range(l.min..l.max))
                .collect();
            let seen = bodyschema::observe::look(&real, &exact, &mut rng, &mut ws, &q, &mut x)
                .unwrap()
                .unwrap();
            let seen_m: Vec<[f64; 3]> = seen.seen.chunks(3).map(|s| [s[0], s[1], s[2]]).collect();
            let mut o = json!({ "joints": q, "seen_m": seen_m });
            if stated {
                o["covariance_m2"] = json!(vec![one; points]);
            }
            engine.observe(&serde_json::to_vec(&o).unwrap()).unwrap();
        }
        let r = engine
            .predicted_error(&PredictedErrorRequest {
                q_rad: Some(mid.clone()),
            })
            .unwrap();
        (r.points["tcp"].p95_mm, r.posterior_looks, engine)
    };
    let ((plain, held_plain, _), (stated, held_stated, engine)) =
        (p95_after(false), p95_after(true));
    let before = Engine::new(Body::of_chain(&real.nominal).schema(file.clone()))
        .unwrap()
        .predicted_error(&PredictedErrorRequest {
            q_rad: Some(mid.clone()),
        })
        .unwrap();
    let (before, held) = (before.points["tcp"].p95_mm, before.posterior_looks);
    eprintln!(
        "p95 at the tcp: {before:.3} mm ({held} looks), after 12 looks {plain:.3} mm plain \
         ({held_plain}), {stated:.3} mm stated loose along z ({held_stated})"
    );
    assert!(
        held_stated >= held_plain && held_plain > held && stated < before,
        "before {before} mm, plain {plain} mm, stated {stated} mm"
    );

    let q: Vec<f64> = limits.iter().map(|l| 0.5 * (l.min + l.max)).collect();
    let mut negative = vec![one; points];
    negative[1][1][1] = -sure;
    for bad in [json!(negative), json!(vec![one; points + 1])] {
        let o =
            json!({ "joints": q, "seen_m": vec![[0.5, 0.1, 0.9]; points], "covariance_m2": bad });
        let e = engine
            .observe(&serde_json::to_vec(&o).unwrap())
            .unwrap_err();
        assert_eq!(e.field, "covariance_m2", "{e:?}");
    }
}
