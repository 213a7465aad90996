//! A fleet of `bodyschema serve` processes of one robot and the library's client: the load
//! spread over the instances, no answer lost when one is killed, an observation taken once.
#![cfg(feature = "service")]

use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bodyschema::service::client::{Client, ClientConfig};
use bodyschema::service::server::zenoh_config;

use crate::common::{Killed as Instance, free_endpoint};

fn serve(endpoint: &str, prefix: &str) -> Instance {
    Instance(
        Command::new(env!("CARGO_BIN_EXE_bodyschema"))
            .args(["serve", "--exact", "--no-multicast", "--listen", endpoint])
            .args(["--prefix", prefix])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    )
}

/// Three instances on their own endpoints and a client connected to all three; a query is
/// answered by each in turn, and one SIGKILLed mid-run loses none of 3,000.
#[test]
fn the_fleet_shares_the_load_and_loses_no_answer_when_an_instance_dies() {
    let prefix = format!("bodyschema/fleet-test-{}", std::process::id());
    let endpoints: Vec<String> = (0..3).map(|_| free_endpoint()).collect();
    let mut instances: Vec<Instance> = endpoints.iter().map(|e| serve(e, &prefix)).collect();
    let mut config =
        ClientConfig::new(zenoh_config(None, &[], &endpoints, false).unwrap(), &prefix);
    config.deadline = Duration::from_secs(5);
    config.attempt = Duration::from_millis(200);
    let client = Arc::new(Client::connect(config).unwrap());
    client.wait_for(3, Duration::from_secs(60)).unwrap();
    let ids = client.instances();
    assert_eq!(ids.len(), 3, "{ids:?}");
    // Before the kill: the share of each instance.
    let counts: Mutex<BTreeMap<String, usize>> = Mutex::new(BTreeMap::new());
    for _ in 0..600 {
        let a = client.ask("fk", b"{}", true).unwrap();
        assert!(a.reply.is_ok(), "{a:?}");
        *counts.lock().unwrap().entry(a.instance).or_default() += 1;
    }
    let counts = counts.into_inner().unwrap();
    assert_eq!(counts.len(), 3, "{counts:?}");
    for (id, n) in &counts {
        assert!(
            (160..=240).contains(n),
            "instance {id} took {n} of 600: {counts:?}"
        );
    }
    // Four callers, 3,000 queries; the first instance is killed after 1,000 answers.
    let answered = Arc::new(AtomicUsize::new(0));
    let retried = Arc::new(AtomicUsize::new(0));
    let killed = Arc::new(Mutex::new(Some(instances.remove(0))));
    let workers: Vec<_> = (0..4)
        .map(|_| {
            let (client, answered, retried, killed) = (
                client.clone(),
                answered.clone(),
                retried.clone(),
                killed.clone(),
            );
            std::thread::spawn(move || {
                for _ in 0..750 {
                    let a = client.ask("fk", b"{}", true).unwrap();
                    assert!(a.reply.is_ok(), "{a:?}");
                    retried.fetch_add(a.attempts - 1, Ordering::Relaxed);
                    if answered.fetch_add(1, Ordering::Relaxed) == 1000 {
                        // SIGKILL: no shutdown, no goodbye on the network.
                        drop(killed.lock().unwrap().take());
                    }
                }
            })
        })
        .collect();
    for w in workers {
        w.join().unwrap();
    }
    assert_eq!(answered.load(Ordering::Relaxed), 3000);
    assert!(
        killed.lock().unwrap().is_none(),
        "the instance was never killed"
    );
    // The dead instance's token goes when its session does.
    let until = Instant::now() + Duration::from_secs(20);
    while client.instances().len() != 2 {
        assert!(Instant::now() < until, "{:?}", client.instances());
        std::thread::sleep(Duration::from_millis(20));
    }
    let left = client.instances();
    assert!(left.iter().all(|i| ids.contains(i)), "{left:?} {ids:?}");
    drop(instances);
}

/// Observations with one id published five times are taken once, by each instance.
#[test]
fn an_observation_is_taken_once_however_often_it_is_published() {
    use bodyschema::body::{Arms, Body, Knowledge};
    use bodyschema::kinematics::builtin;
    use bodyschema::schema::shipped;
    use bodyschema::service::Engine;
    use bodyschema::service::protocol::{Observation, SchemaReply};
    use bodyschema::service::server::{Service, ServiceConfig};
    let model = builtin::load("icub").unwrap();
    let schema = shipped::load(shipped::ICUB).unwrap();
    let endpoint = free_endpoint();
    let engine = Engine::new(
        Body::of_model(&model)
            .arms(Arms::Both, true)
            .knowledge(&Knowledge::Schema(Box::new(schema))),
    )
    .unwrap();
    let service = Service::start(
        engine,
        ServiceConfig::new(
            zenoh_config(None, std::slice::from_ref(&endpoint), &[], false).unwrap(),
        ),
    )
    .unwrap();
    let client = Client::connect(ClientConfig::new(
        zenoh_config(None, &[], &[endpoint], false).unwrap(),
        service.prefix(),
    ))
    .unwrap();
    client.wait_for(1, Duration::from_secs(20)).unwrap();
    assert_eq!(client.instances(), vec![service.instance().to_string()]);
    let obs = |id: Option<&str>| Observation {
        joints: vec![0.1; 10],
        seen_m: vec![[0.3, -0.2, 0.1]],
        covariance_m2: None,
        id: id.map(str::to_string),
        change: None,
    };
    for _ in 0..5 {
        client.observe(&obs(Some("camera-1/frame-7"))).unwrap();
    }
    let fresh = client.observe(&obs(None)).unwrap();
    assert!(fresh.ends_with("-0"), "{fresh}");
    let too_long = "x".repeat(129);
    client.observe(&obs(Some(&too_long))).unwrap();
    let until = Instant::now() + Duration::from_secs(20);
    let s = loop {
        let a = client.ask("schema", b"{}", true).unwrap();
        let s: SchemaReply = serde_json::from_slice(&a.reply.unwrap()).unwrap();
        if s.observations + s.duplicates >= 7 {
            break s;
        }
        assert!(Instant::now() < until, "{s:?}");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(
        (s.observations, s.duplicates, s.malformed),
        (3, 4, 1),
        "{s:?}"
    );
    assert!(s.last_error.as_deref().unwrap().starts_with("id:"), "{s:?}");
    service.shutdown(Duration::from_secs(5));
}

/// A bad client configuration is refused naming what is wrong.
#[test]
fn a_client_refuses_a_wildcard_prefix_and_a_zero_deadline() {
    let zenoh = || zenoh_config(None, &[], &[], false).unwrap();
    let e = Client::connect(ClientConfig::new(zenoh(), "bodyschema/*"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("bodyschema/*"), "{e}");
    let mut c = ClientConfig::new(zenoh(), "bodyschema/icub");
    c.deadline = Duration::ZERO;
    let e = Client::connect(c).err().unwrap().to_string();
    assert!(e.contains("deadline"), "{e}");
}

/// A router topology on localhost: one `bodyschema router`, two instances and a client all
/// connected to it as Zenoh clients. The queries are shared; the router is SIGKILLed and started
/// again on the same port, and the instances and the client reconnect and answer without a
/// restart.
#[test]
fn instances_behind_a_router_reconnect_when_it_comes_back() {
    let router_at = free_endpoint();
    let prefix = format!("bodyschema/router-test-{}", std::process::id());
    let router = || {
        Instance(
            Command::new(env!("CARGO_BIN_EXE_bodyschema"))
                .args(["router", "--no-multicast", "--listen", &router_at])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap(),
        )
    };
    // A Zenoh client's session opens only once its router listens.
    let listening = || {
        let addr = router_at.strip_prefix("tcp/").unwrap().to_string();
        let until = Instant::now() + Duration::from_secs(30);
        while std::net::TcpStream::connect(&addr).is_err() {
            assert!(
                Instant::now() < until,
                "the router never listened on {addr}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    let mut r = router();
    listening();
    let instances: Vec<Instance> = (0..2)
        .map(|_| {
            Instance(
                Command::new(env!("CARGO_BIN_EXE_bodyschema"))
                    .args([
                        "serve",
                        "--exact",
                        "--mode",
                        "client",
                        "--connect",
                        &router_at,
                    ])
                    .args(["--prefix", &prefix])
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap(),
            )
        })
        .collect();
    let mut z = zenoh_config(None, &[], std::slice::from_ref(&router_at), false).unwrap();
    z.insert_json5("mode", "\"client\"").unwrap();
    let mut config = ClientConfig::new(z, &prefix);
    config.deadline = Duration::from_secs(5);
    let client = Client::connect(config).unwrap();
    client.wait_for(2, Duration::from_secs(60)).unwrap();
    let share = |n: usize| {
        let mut counts: BTreeMap<String, usize> = BTreeMap::new();
        for _ in 0..n {
            let a = client.ask("fk", b"{}", true).unwrap();
            assert!(a.reply.is_ok(), "{a:?}");
            *counts.entry(a.instance).or_default() += 1;
        }
        counts
    };
    let before = share(200);
    assert_eq!(before.len(), 2, "{before:?}");
    assert!(
        before.values().all(|n| (80..=120).contains(n)),
        "{before:?}"
    );
    // The router goes away: nothing is routed; it comes back on the same port.
    drop(r);
    std::thread::sleep(Duration::from_millis(500));
    r = router();
    listening();
    let until = Instant::now() + Duration::from_secs(60);
    while client.instances().len() < 2 {
        assert!(Instant::now() < until, "{:?}", client.instances());
        std::thread::sleep(Duration::from_millis(50));
    }
    let after = share(200);
    assert_eq!(after.len(), 2, "{after:?}");
    drop((r, instances));
}
