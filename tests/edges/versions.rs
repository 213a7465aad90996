//! The followed schema's versions: saved as observations move it, restored at start, rolled
//! back on request, refused for another robot; a damaged or unwritable store keeps the last good
//! version; and 200 writers killed mid-save leave a whole version that holds every save they
//! acknowledged.
#![cfg(feature = "service")]

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use bodyschema::body::{Arms, Body, Knowledge};
use bodyschema::kinematics::{Chain, builtin};
use bodyschema::observe::{babble_seen, camera::Camera, real_body::RealBody};
use bodyschema::schema::shipped;
use bodyschema::service::Engine;
use bodyschema::service::protocol::*;
use bodyschema::service::versions::Versions;
use rand::{RngExt, SeedableRng};
use serde_json::json;

use crate::common::{Killed, free_endpoint};

fn icub_engine() -> Engine {
    let model = builtin::load("icub").unwrap();
    Engine::new(
        Body::of_model(&model)
            .arms(Arms::Both, true)
            .knowledge(&Knowledge::Schema(Box::new(
                shipped::load(shipped::ICUB).unwrap(),
            ))),
    )
    .unwrap()
}

/// Observations of the iCub's right palm holding a `tool_mm` tool, the first announcing it.
fn tool_observations(tool_mm: f64, n: usize, seed: u64) -> Vec<Vec<u8>> {
    let model = builtin::load("icub").unwrap();
    let chain = Chain::named(model, "right_arm_torso")
        .unwrap()
        .with_points(&["r_palm"])
        .unwrap();
    let mut body = RealBody::nominal(&chain);
    body.grasp([0.0, 0.0, tool_mm]).unwrap();
    let seen = babble_seen(&body, &Camera::perfect(), n, seed, None).unwrap();
    (0..n)
        .map(|i| {
            let x = seen.data.positions_of(i);
            let mut o = json!({ "joints": seen.data.joints_of(i), "seen_m": [[x[0], x[1], x[2]]] });
            if i == 0 {
                o["change"] = json!("tool");
            }
            serde_json::to_vec(&o).unwrap()
        })
        .collect()
}

fn palm(e: &Engine) -> [f64; 3] {
    e.fk(&FkRequest { q_rad: None }).unwrap().schema_mm["r_palm"]
}

fn apart(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn versions_are_saved_restored_rolled_back_and_kept_when_saving_fails() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("icub");
    let mut engine = icub_engine();
    let start = palm(&engine);
    let said = engine
        .keep_versions(Versions::open(&store, "icub").unwrap())
        .unwrap();
    assert!(said.contains("saved the schema as version 1"), "{said}");
    for o in tool_observations(120.0, 60, 3) {
        engine.observe_all([o.as_slice()]);
    }
    let held = palm(&engine);
    assert!(apart(held, start) > 100.0, "the tool was not followed");
    let v = engine.versions_reply().unwrap();
    let current = v.current.clone().unwrap();
    assert!(
        current.seq > 1 && current.parent == Some(current.seq - 1),
        "{current:?}"
    );
    assert_eq!(current.absorbed, engine.schema_reply().accepted);
    assert_eq!(v.versions.last(), Some(&current));
    assert_eq!(v.versions[0].reason, "start");
    let req: ReachRequest =
        serde_json::from_value(json!({ "targets": { "r_palm": [-300.0, 60.0, 20.0] } })).unwrap();
    assert_eq!(
        engine.reach(&req, None).unwrap().reply.schema_version,
        Some(current.seq)
    );

    // A restart resumes from the latest version: the tool is still held, the counts go on.
    let mut again = icub_engine();
    let said = again
        .keep_versions(Versions::open(&store, "icub").unwrap())
        .unwrap();
    assert!(
        said.contains(&format!("restored version {}", current.seq)),
        "{said}"
    );
    assert!(apart(palm(&again), held) < 1e-6);
    assert_eq!(again.version().unwrap(), current);

    // Back to the first version: a new one, its parent the first; the tool is gone.
    let made = again.rollback(&RollbackRequest { version: 1 }).unwrap();
    assert_eq!((made.seq, made.parent), (current.seq + 1, Some(1)));
    assert_eq!(made.reason, "rollback to 1");
    assert!(apart(palm(&again), start) < 1e-6);
    let e = again
        .rollback(&RollbackRequest { version: 999 })
        .unwrap_err();
    assert_eq!(e.field, "version", "{e:?}");

    // A damaged latest version is passed over, naming it; the one before is restored.
    let latest = store.join(format!("v{:012}.bsv", made.seq));
    let mut bytes = std::fs::read(&latest).unwrap();
    let n = bytes.len();
    bytes[n - 10] ^= 0xff;
    std::fs::write(&latest, bytes).unwrap();
    let mut third = icub_engine();
    let said = third
        .keep_versions(Versions::open(&store, "icub").unwrap())
        .unwrap();
    assert!(
        said.contains("damaged") && said.contains(&format!("restored version {}", current.seq)),
        "{said}"
    );

    // Another robot's versions are refused, naming both robots.
    let e = Versions::open(&store, "staubli-tx90l")
        .unwrap()
        .latest()
        .unwrap_err()
        .to_string();
    assert!(e.contains("'icub'") && e.contains("'staubli-tx90l'"), "{e}");

    // The store goes away under a running service: the save fails, the error says which
    // version is still the latest, and the service goes on.
    std::fs::remove_dir_all(&store).unwrap();
    std::fs::write(&store, b"not a folder").unwrap();
    let before = third.version().unwrap();
    for o in tool_observations(60.0, 30, 4) {
        third.observe_all([o.as_slice()]);
    }
    let s = third.schema_reply();
    let e = s.last_error.unwrap();
    assert!(
        e.contains("saving version")
            && e.contains(&format!("version {} is still the latest", before.seq)),
        "{e}"
    );
    assert_eq!(third.version().unwrap(), before);
}

/// Run by [`a_writer_killed_mid_save_leaves_a_whole_version_with_all_it_acknowledged`] in a
/// child process: saves versions as fast as it can and says after each that it is saved.
#[test]
#[ignore = "a child of the kill test"]
fn versions_child_saves_until_killed() {
    let Some(dir) = std::env::var_os("BODYSCHEMA_VERSIONS_CHILD") else {
        return;
    };
    let versions = Versions::open(Path::new(&dir), "icub").unwrap();
    let schema = shipped::load(shipped::ICUB).unwrap();
    let (latest, _) = versions.latest().unwrap();
    let (mut seq, mut taken) = latest.map_or((0, 0), |(r, _)| (r.seq, r.observations));
    loop {
        taken += 7;
        let r = versions
            .save(
                seq + 1,
                (seq > 0).then_some(seq),
                &schema,
                (taken, taken),
                &[],
                "observations",
            )
            .unwrap();
        seq = r.seq;
        println!("acked {seq} {taken}");
    }
}

#[test]
fn a_writer_killed_mid_save_leaves_a_whole_version_with_all_it_acknowledged() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("icub");
    let me = std::env::current_exe().unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let (mut acked, mut kills_mid_run) = ((0u64, 0u64), 0);
    let t0 = Instant::now();
    for round in 0..200 {
        let mut child = Command::new(&me)
            .args([
                "--exact",
                "versions::versions_child_saves_until_killed",
                "--ignored",
                "--nocapture",
            ])
            .env("BODYSCHEMA_VERSIONS_CHILD", &store)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let out = child.stdout.take().unwrap();
        let reader = std::thread::spawn(move || {
            BufReader::new(out)
                .lines()
                .map_while(|l| l.ok())
                .filter_map(|l| {
                    let mut w = l.strip_prefix("acked ")?.split(' ');
                    Some((
                        w.next()?.parse::<u64>().ok()?,
                        w.next()?.parse::<u64>().ok()?,
                    ))
                })
                .last()
        });
        std::thread::sleep(Duration::from_micros(rng.random_range(5_000..40_000)));
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        if let Some(a) = reader.join().unwrap() {
            kills_mid_run += 1;
            acked = a;
        }
        let versions = Versions::open(&store, "icub").unwrap();
        let (latest, skipped) = versions.latest().unwrap();
        assert!(skipped.is_empty(), "round {round}: {skipped:?}");
        if acked.0 == 0 {
            continue;
        }
        let (r, schema) = latest.unwrap_or_else(|| panic!("round {round}: no version"));
        assert!(
            r.seq >= acked.0 && r.observations >= acked.1,
            "round {round}: {r:?} < {acked:?}"
        );
        assert_eq!(schema.meta.robot, "icub");
        acked = (r.seq, r.observations);
        // No temporary file is left once the store is opened again.
        for e in std::fs::read_dir(&store).unwrap() {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            assert!(
                name.ends_with(".bsv") && name.starts_with('v'),
                "round {round}: {name}"
            );
        }
    }
    assert!(
        kills_mid_run >= 150,
        "only {kills_mid_run} of 200 children were saving when killed"
    );
    eprintln!(
        "200 writers killed: {kills_mid_run} while saving, the last at version {}; {:.1} s",
        acked.0,
        t0.elapsed().as_secs_f64()
    );
}

/// `serve --versions`: a version acknowledged on `schema` survives a SIGKILL of the process, and
/// the restarted service answers with it.
#[test]
fn a_killed_service_restarts_from_the_version_it_acknowledged() {
    use bodyschema::service::client::{Client, ClientConfig};
    use bodyschema::service::server::zenoh_config;
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("icub");
    let endpoint = free_endpoint();
    let prefix = format!("bodyschema/versions-test-{}", std::process::id());
    let serve = || {
        Command::new(env!("CARGO_BIN_EXE_bodyschema"))
            .args([
                "serve",
                "--no-multicast",
                "--listen",
                &endpoint,
                "--prefix",
                &prefix,
            ])
            .arg("--versions")
            .arg(&store)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let connect = || {
        let c = Client::connect(ClientConfig::new(
            zenoh_config(None, &[], std::slice::from_ref(&endpoint), false).unwrap(),
            &prefix,
        ))
        .unwrap();
        c.wait_for(1, Duration::from_secs(30)).unwrap();
        c
    };
    let schema = |c: &Client| -> SchemaReply {
        serde_json::from_slice(&c.ask("schema", b"{}", true).unwrap().reply.unwrap()).unwrap()
    };
    let mut first = serve();
    let c = connect();
    let observations = tool_observations(120.0, 40, 5);
    let n = observations.len() as u64;
    for o in &observations {
        let o: Observation = serde_json::from_slice(o).unwrap();
        c.observe(&o).unwrap();
    }
    let until = Instant::now() + Duration::from_secs(30);
    let acked = loop {
        if let Some(v) = schema(&c).version.filter(|v| v.observations >= n) {
            break v;
        }
        assert!(Instant::now() < until, "{:?}", schema(&c));
        std::thread::sleep(Duration::from_millis(20));
    };
    let fk = |c: &Client| -> FkReply {
        serde_json::from_slice(&c.ask("fk", b"{}", true).unwrap().reply.unwrap()).unwrap()
    };
    let held = fk(&c).schema_mm["r_palm"];
    first.kill().unwrap();
    first.wait().unwrap();
    drop(c);
    let mut second = serve();
    let c = connect();
    let s = schema(&c);
    assert_eq!(s.version.as_ref(), Some(&acked), "{s:?}");
    assert!(apart(fk(&c).schema_mm["r_palm"], held) < 1e-6);
    let versions: VersionsReply =
        serde_json::from_slice(&c.ask("versions", b"{}", true).unwrap().reply.unwrap()).unwrap();
    assert_eq!(versions.current, Some(acked));
    second.kill().unwrap();
    second.wait().unwrap();
}

/// Three `serve --versions` instances, each with a folder of its own, converge on one followed
/// schema: the leader (the smallest id) absorbs the observations and the others take its
/// versions; one started late takes the latest at once; when the leader is SIGKILLed the next
/// one leads on from the latest version, its next version's parent that one.
#[test]
fn a_fleets_instances_converge_on_the_leaders_versions() {
    use bodyschema::service::client::{Client, ClientConfig};
    use bodyschema::service::server::zenoh_config;
    use zenoh::Wait;
    let dir = tempfile::tempdir().unwrap();
    let prefix = format!("bodyschema/converge-test-{}", std::process::id());
    let endpoints: Vec<String> = (0..3).map(|_| free_endpoint()).collect();
    let serve = |k: usize| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_bodyschema"));
        c.args([
            "serve",
            "--no-multicast",
            "--listen",
            &endpoints[k],
            "--prefix",
            &prefix,
        ])
        .arg("--versions")
        .arg(dir.path().join(format!("instance-{k}")));
        if k > 0 {
            c.args(["--connect", &endpoints[..k].join(",")]);
        }
        let mut child = c
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Its id, from the line it prints once it serves; the rest of its log is drained.
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        let id = lines
            .by_ref()
            .map_while(|l| l.ok())
            .find_map(|l| {
                Some(
                    l.split(" as instance ")
                        .nth(1)?
                        .split(' ')
                        .next()?
                        .to_string(),
                )
            })
            .expect("serve said which instance it is");
        std::thread::spawn(move || lines.for_each(drop));
        (id, Killed(child))
    };
    let mut instances = vec![Some(serve(0)), Some(serve(1))];
    let session = zenoh::open(zenoh_config(None, &[], &endpoints, false).unwrap())
        .wait()
        .unwrap();
    let client = Client::connect(ClientConfig::new(
        zenoh_config(None, &[], &endpoints, false).unwrap(),
        &prefix,
    ))
    .unwrap();
    client.wait_for(2, Duration::from_secs(30)).unwrap();
    // One instance's answer to `kind` (this session may still be learning of it: asked again).
    let ask_one = |id: &str, kind: &str| -> Vec<u8> {
        let until = Instant::now() + Duration::from_secs(20);
        loop {
            let replies = session
                .get(format!("{prefix}/instances/{id}/{kind}"))
                .timeout(Duration::from_secs(5))
                .wait()
                .unwrap();
            if let Ok(r) = replies.recv() {
                return r.result().unwrap().payload().to_bytes().into_owned();
            }
            assert!(Instant::now() < until, "{id} never answered {kind}");
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    let schema_of =
        |id: &str| -> SchemaReply { serde_json::from_slice(&ask_one(id, "schema")).unwrap() };
    // Every live instance on one version (and, with `n`, past `n` observations).
    let converged = |n: u64| -> VersionRecord {
        let until = Instant::now() + Duration::from_secs(30);
        loop {
            let ids = client.instances();
            let v: Vec<Option<VersionRecord>> = ids.iter().map(|i| schema_of(i).version).collect();
            if let Some(Some(first)) = v.first()
                && first.observations >= n
                && v.iter().all(|x| x.as_ref() == Some(first))
            {
                return first.clone();
            }
            assert!(Instant::now() < until, "not converged: {v:?}");
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    let ids = client.instances();
    let leader = ids.iter().min().unwrap().clone();
    assert!(
        ids.iter()
            .all(|i| schema_of(i).leader.as_deref() == Some(leader.as_str()))
    );
    let feed = |tool_mm: f64, n: usize, seed: u64| {
        for o in tool_observations(tool_mm, n, seed) {
            client
                .observe(&serde_json::from_slice(&o).unwrap())
                .unwrap();
        }
    };
    feed(120.0, 40, 6);
    let first = converged(40);
    assert!(first.seq > 1, "{first:?}");
    let followers: Vec<String> = ids.iter().filter(|i| **i != leader).cloned().collect();
    assert!(followers.iter().all(|f| schema_of(f).left_to_leader >= 40));

    // One started late takes the latest version at once.
    instances.push(Some(serve(2)));
    client.wait_for(3, Duration::from_secs(30)).unwrap();
    assert_eq!(converged(40), first);

    // The leader dies; the next one leads on from the latest version.
    let k = instances
        .iter()
        .position(|i| i.as_ref().is_some_and(|(id, _)| *id == leader))
        .unwrap();
    drop(instances[k].take());
    let until = Instant::now() + Duration::from_secs(30);
    while client.instances().contains(&leader) {
        assert!(Instant::now() < until);
        std::thread::sleep(Duration::from_millis(20));
    }
    feed(60.0, 30, 7);
    let next = converged(first.observations + 30);
    assert!(next.seq > first.seq, "{next:?} after {first:?}");
    // Each observation taken once in the fleet: what the new leader held of those the old one
    // had absorbed was known by id from its versions.
    assert_eq!(next.observations, first.observations + 30, "{next:?}");
    let new_leader = client.instances().into_iter().min().unwrap();
    let versions: VersionsReply =
        serde_json::from_slice(&ask_one(&new_leader, "versions")).unwrap();
    let after: Vec<&VersionRecord> = versions
        .versions
        .iter()
        .filter(|v| v.seq > first.seq)
        .collect();
    assert_eq!(after[0].parent, Some(first.seq), "{after:?}");
}
