//! The service under a mixed hostile load, in a test binary of its own (cargo runs test binaries
//! one after another), so that no other test shares the cores: good queries keep being answered quickly while heavy ones fired in bursts
//! are cut off by their deadline, and the service is idle again as soon as the load ends.
#![cfg(feature = "service")]

use std::time::Duration;

use bodyschema::kinematics::builtin;
use bodyschema::pmp::preset::Knowledge;
use bodyschema::schema::shipped;
use bodyschema::service::Engine;
use bodyschema::service::bench::{heavy_requests, run_mixed};
use bodyschema::service::server::{Service, ServiceConfig, zenoh_config};

#[test]
fn good_queries_stay_fast_while_heavy_ones_are_cut_off() {
    let model = builtin::load("icub").unwrap();
    let schema = shipped::load("icub-right_arm_torso").unwrap();
    let engine = Engine::two_arms(&model, &Knowledge::Schema(Box::new(schema))).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let mut cfg =
        ServiceConfig::new(zenoh_config(None, std::slice::from_ref(&ep), &[], false).unwrap());
    let deadline = Duration::from_millis(300);
    cfg.deadline = deadline;
    let service = Service::start(engine, cfg).unwrap();
    let prefix = service.prefix().to_string();
    let client = zenoh_config(None, &[], &[ep], false).unwrap();
    // Reachable right-palm targets in front of the iCub.
    let good: Vec<Vec<u8>> = (0..20)
        .map(|i| {
            let y = 100.0 + 4.0 * i as f64;
            serde_json::to_vec(&serde_json::json!({ "targets": { "r_palm": [-300.0, y, 20.0] } }))
                .unwrap()
        })
        .collect();
    let m = run_mixed(
        &client,
        &prefix,
        &good,
        &heavy_requests("r_palm"),
        2,
        16,
        3.0,
    )
    .unwrap();
    eprintln!("{m:?}");
    assert_eq!(m.good_errors, 0, "{m:?}");
    assert!(m.good > 100, "{m:?}");
    // `bench-service --mixed` measures the p99 (under 5 ms on 2 cores); the margin here is
    // for a shared machine and other work on it.
    assert!(m.good_p99_ms < 40.0, "{m:?}");
    assert_eq!(
        m.heavy_unanswered, 0,
        "every heavy query got a reply: {m:?}"
    );
    assert!(m.heavy_cut > 0, "the deadline cut heavy queries: {m:?}");
    assert_eq!(
        m.heavy_answered + m.heavy_cut + m.heavy_refused,
        m.heavy_sent,
        "{m:?}"
    );
    assert!(
        m.heavy_max_ms < deadline.as_secs_f64() * 1e3 + 700.0,
        "a heavy query's reply came long after its deadline: {m:?}"
    );
    assert!(m.idle_after_ms < 1000.0, "still busy after the load: {m:?}");
    let r = service.shutdown(Duration::from_secs(2));
    assert_eq!(r.stats.cut as usize, m.heavy_cut, "{r:?}");
    assert_eq!(r.stats.panics, 0);
    assert!(r.stats.heavy as usize >= m.heavy_sent, "{r:?}");
}
