//! A service that admits only peers with certificates (mutual TLS) and lets only writers change
//! the body (Zenoh's access control), with certificates made here: a writer's observations are
//! taken; a reader may query but its observations and motions are not; a peer whose certificate
//! another authority signed, and a peer without TLS, get nothing.
#![cfg(feature = "service")]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::common::free_port;
use bodyschema::body::{Arms, Body, Knowledge};
use bodyschema::kinematics::builtin;
use bodyschema::schema::shipped;
use bodyschema::service::Engine;
use bodyschema::service::client::{Client, ClientConfig};
use bodyschema::service::protocol::{Observation, SchemaReply};
use bodyschema::service::server::{Service, ServiceConfig, Tls, Trust, zenoh_config};
use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair};

/// An authority: its certificate on disk, and what signs with it.
struct Authority {
    cert: PathBuf,
    issuer: Issuer<'static, KeyPair>,
}

fn authority(dir: &Path, name: &str) -> Authority {
    let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
    p.distinguished_name.push(DnType::CommonName, name);
    p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    let key = KeyPair::generate().unwrap();
    let cert = p.self_signed(&key).unwrap();
    let path = dir.join(format!("{name}.pem"));
    std::fs::write(&path, cert.pem()).unwrap();
    Authority {
        cert: path,
        issuer: Issuer::new(p, key),
    }
}

/// A certificate with common name `cn` signed by `ca`, valid for 127.0.0.1 and localhost.
fn issued(dir: &Path, ca: &Authority, cn: &str, file: &str) -> Tls {
    let mut p = CertificateParams::new(vec!["127.0.0.1".to_string(), "localhost".into()]).unwrap();
    p.distinguished_name.push(DnType::CommonName, cn);
    let key = KeyPair::generate().unwrap();
    let cert = p.signed_by(&key, &ca.issuer).unwrap();
    let (c, k) = (
        dir.join(format!("{file}.pem")),
        dir.join(format!("{file}.key")),
    );
    std::fs::write(&c, cert.pem()).unwrap();
    std::fs::write(&k, key.serialize_pem()).unwrap();
    Tls {
        root_ca: ca.cert.clone(),
        certificate: c,
        private_key: k,
    }
}

fn client(endpoint: &str, tls: Option<&Tls>, prefix: &str) -> Client {
    let mut z = zenoh_config(None, &[], &[endpoint.to_string()], false).unwrap();
    if let Some(t) = tls {
        t.apply(&mut z).unwrap();
    }
    let mut c = ClientConfig::new(z, prefix);
    c.deadline = Duration::from_millis(1500);
    Client::connect(c).unwrap()
}

fn observation(id: &str) -> Observation {
    Observation {
        joints: vec![0.1; 10],
        seen_m: vec![[0.3, -0.2, 0.1]],
        covariance_m2: None,
        id: Some(id.to_string()),
        change: None,
    }
}

fn schema(c: &Client) -> SchemaReply {
    let a = c.ask("schema", b"{}", true).unwrap();
    serde_json::from_slice(&a.reply.unwrap()).unwrap()
}

#[test]
fn only_the_robots_certificates_change_the_body_and_readers_only_query() {
    let dir = tempfile::tempdir().unwrap();
    let ca = authority(dir.path(), "bodyschema-test-ca");
    let other_ca = authority(dir.path(), "someone-elses-ca");
    let service_tls = issued(dir.path(), &ca, "bodyschema-service", "service");
    let sensor = issued(dir.path(), &ca, "robot-sensor", "sensor");
    let reader = issued(dir.path(), &ca, "dashboard", "reader");
    let unnamed = issued(dir.path(), &ca, "visitor", "visitor");
    let impostor = issued(dir.path(), &other_ca, "robot-sensor", "impostor");

    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let model = builtin::load("icub").unwrap();
    let engine =
        || {
            Engine::new(Body::of_model(&model).arms(Arms::Both, true).knowledge(
                &Knowledge::Schema(Box::new(shipped::load(shipped::ICUB).unwrap())),
            ))
            .unwrap()
        };
    let prefix = format!("bodyschema/trust-test-{}", std::process::id());
    let trust = Trust {
        tls: service_tls,
        writers: vec!["robot-sensor".into(), "bodyschema-service".into()],
        readers: vec!["dashboard".into()],
    };
    // A plain TCP listener beside the TLS one is refused, naming it.
    let mut open = ServiceConfig::new(
        zenoh_config(
            None,
            &[format!("tcp/127.0.0.1:{}", free_port())],
            &[],
            false,
        )
        .unwrap(),
    );
    open.prefix = Some(prefix.clone());
    open.trust = Some(trust.clone());
    let e = Service::start(engine(), open).err().unwrap().to_string();
    assert!(e.contains("listen endpoint tcp/127.0.0.1"), "{e}");

    let mut config = ServiceConfig::new(
        zenoh_config(None, std::slice::from_ref(&endpoint), &[], false).unwrap(),
    );
    config.prefix = Some(prefix.clone());
    config.trust = Some(trust);
    let service = Service::start(engine(), config).unwrap();

    let writer = client(&endpoint, Some(&sensor), &prefix);
    writer.wait_for(1, Duration::from_secs(20)).unwrap();
    let dashboard = client(&endpoint, Some(&reader), &prefix);
    dashboard.wait_for(1, Duration::from_secs(20)).unwrap();
    // Readers query.
    let fk = dashboard.ask("fk", b"{}", true).unwrap();
    assert!(fk.reply.is_ok(), "{fk:?}");
    let reach = br#"{"targets": {"r_palm": [-300.0, 60.0, 20.0]}, "execute": true}"#;
    // A motion is executed only on the execute key, which readers cannot ask.
    let on_reach = dashboard.ask("reach", reach, false).unwrap();
    let e = on_reach.reply.unwrap_err();
    assert_eq!(e.field, "execute", "{e:?}");
    assert!(e.message.contains(&format!("{prefix}/execute")), "{e:?}");
    let denied = dashboard.ask("execute", reach, false);
    let e = denied
        .expect_err("a reader's execute was answered")
        .to_string();
    assert!(e.contains("no answer") || e.contains("no instance"), "{e}");
    // The writer's motion is the service's first: the reader's never ran.
    let executed = writer.ask("execute", reach, false).unwrap();
    let reply: serde_json::Value = serde_json::from_slice(&executed.reply.unwrap()).unwrap();
    assert_eq!(reply["motion"], 1, "{reply}");
    // A motion with an id runs once, however often it is asked: a repeat gets the first answer.
    let with_id = br#"{"targets": {"r_palm": [-300.0, 60.0, 20.0]}, "id": "sensor-move-1"}"#;
    let motion = |c: &Client, body: &[u8]| -> serde_json::Value {
        let a = c.ask("execute", body, false).unwrap();
        serde_json::from_slice::<serde_json::Value>(&a.reply.unwrap()).unwrap()["motion"].clone()
    };
    assert_eq!(motion(&writer, with_id), 2);
    assert_eq!(motion(&writer, with_id), 2);
    let other = br#"{"targets": {"r_palm": [-300.0, 60.0, 20.0]}, "id": "sensor-move-2"}"#;
    assert_eq!(motion(&writer, other), 3);
    let e = writer
        .ask(
            "reach",
            br#"{"targets": {"r_palm": [-300.0, 60.0, 20.0]}, "id": "x"}"#,
            true,
        )
        .unwrap()
        .reply
        .unwrap_err();
    assert_eq!(e.field, "id", "{e:?}");

    // Peers that never get a link: a certificate another authority signed, and no TLS at all; a
    // certificate of ours whose name is on neither list gets a link and no rule.
    let strangers = [
        client(&endpoint, Some(&impostor), &prefix),
        client(&format!("tcp/127.0.0.1:{port}"), None, &prefix),
        client(&endpoint, Some(&unnamed), &prefix),
    ];
    for s in &strangers {
        assert!(
            s.wait_for(1, Duration::from_secs(2)).is_err(),
            "a stranger saw the instance"
        );
        assert!(s.ask("fk", b"{}", true).is_err(), "a stranger was answered");
    }
    // Everyone publishes observations; only the writer's are taken.
    for k in 0..5 {
        for (who, c) in [("impostor", &strangers[0]), ("tcp", &strangers[1])] {
            c.observe(&observation(&format!("{who}-{k}"))).unwrap();
        }
        strangers[2]
            .observe(&observation(&format!("visitor-{k}")))
            .unwrap();
        dashboard
            .observe(&observation(&format!("reader-{k}")))
            .unwrap();
    }
    for k in 0..3 {
        writer
            .observe(&observation(&format!("sensor-{k}")))
            .unwrap();
    }
    let until = Instant::now() + Duration::from_secs(20);
    while schema(&writer).observations < 3 {
        assert!(Instant::now() < until, "{:?}", schema(&writer));
        std::thread::sleep(Duration::from_millis(20));
    }
    // Time for anything else in flight to arrive, then nothing more was taken.
    std::thread::sleep(Duration::from_millis(500));
    let s = schema(&dashboard);
    assert_eq!(
        (s.observations, s.duplicates, s.malformed),
        (3, 0, 0),
        "{s:?}"
    );
    service.shutdown(Duration::from_secs(5));
}

/// Bad trust settings are refused naming what is wrong, before any session opens.
#[test]
fn trust_settings_are_checked() {
    let dir = tempfile::tempdir().unwrap();
    let ca = authority(dir.path(), "ca");
    let good = issued(dir.path(), &ca, "robot", "robot");
    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let z = || zenoh_config(None, std::slice::from_ref(&endpoint), &[], false).unwrap();
    let trust = |tls: Tls, writers: &[&str]| Trust {
        tls,
        writers: writers.iter().map(|w| w.to_string()).collect(),
        readers: vec![],
    };
    let e = trust(good.clone(), &[])
        .apply(&mut z(), "p")
        .unwrap_err()
        .to_string();
    assert!(e.contains("writers"), "{e}");
    let e = trust(good.clone(), &["a\nb"])
        .apply(&mut z(), "p")
        .unwrap_err()
        .to_string();
    assert!(e.contains("common name"), "{e}");
    let missing = Tls {
        private_key: dir.path().join("nowhere.key"),
        ..good.clone()
    };
    let e = trust(missing, &["robot"])
        .apply(&mut z(), "p")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("private key") && e.contains("nowhere.key"),
        "{e}"
    );
    let swapped = Tls {
        private_key: good.certificate.clone(),
        ..good.clone()
    };
    let e = trust(swapped, &["robot"])
        .apply(&mut z(), "p")
        .unwrap_err()
        .to_string();
    assert!(e.contains("PRIVATE KEY"), "{e}");
}
