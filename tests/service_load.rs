//! The service under hostile load, in a test binary of its own (cargo runs test binaries one after
//! another), so that no other test shares the cores; its tests take turns ([`ALONE`]):
//! - good queries keep being answered quickly while heavy ones fired in bursts are cut off by
//!   their deadline, and the service is idle again as soon as the load ends;
//! - `serve --web`, as its own process, keeps good queries' p99 within a few times the one it has
//!   beside a plain CPU load of one core (what the attacks cost the machine), and its memory
//!   bounded while slowloris clients, pages that never read and JSON floods run.
#![cfg(feature = "service")]

use std::sync::Mutex;
use std::time::Duration;

use bodyschema::body::{Arms, Body, Knowledge};
use bodyschema::kinematics::builtin;
use bodyschema::schema::shipped;
use bodyschema::service::Engine;
use bodyschema::service::bench::{heavy_requests, run_mixed};
use bodyschema::service::server::{Service, ServiceConfig, zenoh_config};

/// Held by each test for its whole run: the tests measure latency and must not share the cores.
static ALONE: Mutex<()> = Mutex::new(());

#[test]
fn good_queries_stay_fast_while_heavy_ones_are_cut_off() {
    let _alone = ALONE.lock().unwrap_or_else(|p| p.into_inner());
    let model = builtin::load("icub").unwrap();
    let schema = shipped::load("icub-right_arm_torso").unwrap();
    let engine = Engine::new(
        Body::of_model(&model)
            .arms(Arms::Both, true)
            .knowledge(&Knowledge::Schema(Box::new(schema))),
    )
    .unwrap();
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

mod attacks {
    use std::io::{BufRead, BufReader, Read, Write};
    use std::net::{SocketAddr, TcpStream};
    use std::process::{Child, Command, Stdio};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
    use std::time::{Duration, Instant};

    use bodyschema::service::bench::query;
    use bodyschema::service::server::zenoh_config;
    use zenoh::Wait;

    /// `bodyschema serve --web` as its own process (so that its RSS is its own), its stderr
    /// drained and counted.
    pub struct Server {
        pub child: Child,
        pub web: SocketAddr,
        pub zenoh: String,
        pub log_bytes: Arc<AtomicU64>,
        pub log_tail: Arc<std::sync::Mutex<Vec<String>>>,
    }

    impl Server {
        pub fn start() -> Server {
            let port = std::net::TcpListener::bind("127.0.0.1:0")
                .unwrap()
                .local_addr()
                .unwrap()
                .port();
            let zenoh = format!("tcp/127.0.0.1:{port}");
            let mut child = Command::new(env!("CARGO_BIN_EXE_bodyschema"))
                .args(["serve", "--no-multicast", "--web", "127.0.0.1:0"])
                .arg(format!("--listen={zenoh}"))
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
            let web = loop {
                let line = lines.next().expect("serve ended early").unwrap();
                if let Some(a) = line.strip_prefix("web: http://") {
                    break a.trim_end_matches('/').parse().unwrap();
                }
            };
            let log_bytes = Arc::new(AtomicU64::new(0));
            let log_tail = Arc::new(std::sync::Mutex::new(Vec::new()));
            {
                let (bytes, tail) = (log_bytes.clone(), log_tail.clone());
                std::thread::spawn(move || {
                    for l in lines.map_while(|l| l.ok()) {
                        bytes.fetch_add(l.len() as u64 + 1, Ordering::Relaxed);
                        let mut t = tail.lock().unwrap();
                        t.push(l);
                        if t.len() > 50 {
                            t.remove(0);
                        }
                    }
                });
            }
            Server {
                child,
                web,
                zenoh,
                log_bytes,
                log_tail,
            }
        }

        /// The server's resident memory (MB).
        pub fn rss_mb(&self) -> f64 {
            rss_mb(self.child.id())
        }

        pub fn session(&self) -> zenoh::Session {
            let c = zenoh_config(None, &[], std::slice::from_ref(&self.zenoh), false).unwrap();
            zenoh::open(c).wait().unwrap()
        }
    }

    impl Drop for Server {
        fn drop(&mut self) {
            let _ = Command::new("kill")
                .args(["-INT", &self.child.id().to_string()])
                .status();
            let _ = self.child.wait();
        }
    }

    /// A process's resident memory (MB), from /proc/PID/status.
    pub fn rss_mb(pid: u32) -> f64 {
        let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
        s.lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
            .map_or(0.0, |kb| kb / 1024.0)
    }

    /// CPU seconds a process has used, from /proc/PID/stat (`self` for this one).
    pub fn cpu_s(pid: &str) -> f64 {
        let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        // Fields after the command's closing parenthesis; utime and stime are the 12th and 13th.
        let rest = s.rsplit_once(')').map_or("", |(_, r)| r);
        let f: Vec<f64> = rest
            .split_whitespace()
            .skip(11)
            .take(2)
            .filter_map(|v| v.parse().ok())
            .collect();
        f.iter().sum::<f64>() / 100.0
    }

    /// Latencies (ms) of good reach queries sent one at a time, 2 ms apart, for `seconds`.
    pub fn good_queries(
        s: &zenoh::Session,
        prefix: &str,
        good: &[Vec<u8>],
        seconds: f64,
    ) -> Vec<f64> {
        let reach = format!("{prefix}/reach");
        let end = Instant::now() + Duration::from_secs_f64(seconds);
        let mut lat = Vec::new();
        let mut i = 0;
        while Instant::now() < end {
            let t = Instant::now();
            query(s, &reach, &good[i % good.len()]).expect("a good query answered");
            lat.push(t.elapsed().as_secs_f64() * 1e3);
            i += 1;
            std::thread::sleep(Duration::from_millis(2));
        }
        lat.sort_by(f64::total_cmp);
        lat
    }

    /// One core spun until `stop`: a load that costs the machine what the attacks cost it
    /// (server and attackers used about one core between them), without touching the server.
    pub fn burn_a_core(stop: Arc<AtomicBool>) -> std::thread::JoinHandle<u64> {
        std::thread::spawn(move || {
            let mut x = 1u64;
            while !stop.load(Ordering::Relaxed) {
                for _ in 0..10_000 {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            }
            x
        })
    }

    pub fn p99(sorted: &[f64]) -> f64 {
        sorted[((sorted.len() - 1) as f64 * 0.99).round() as usize]
    }

    /// Slowloris: `n` connections sending their head a byte every 200 ms, each replaced when
    /// the server closes it.
    pub fn slowloris(
        web: SocketAddr,
        n: usize,
        stop: Arc<AtomicBool>,
    ) -> Vec<std::thread::JoinHandle<u64>> {
        (0..n)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut closed = 0;
                    while !stop.load(Ordering::SeqCst) {
                        let Ok(mut s) = TcpStream::connect(web) else {
                            std::thread::sleep(Duration::from_millis(50));
                            continue;
                        };
                        let head = b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: aaaaaaaaaaaaa";
                        for b in head.iter().cycle() {
                            if stop.load(Ordering::SeqCst) || s.write_all(&[*b]).is_err() {
                                break;
                            }
                            std::thread::sleep(Duration::from_millis(200));
                        }
                        closed += 1;
                    }
                    closed
                })
            })
            .collect()
    }

    /// Connections that send half a head and close, `per_s` a second.
    pub fn half_heads(
        web: SocketAddr,
        per_s: u64,
        stop: Arc<AtomicBool>,
    ) -> std::thread::JoinHandle<u64> {
        std::thread::spawn(move || {
            let mut n = 0;
            let t = Instant::now();
            while !stop.load(Ordering::SeqCst) {
                if let Ok(mut s) = TcpStream::connect(web) {
                    let _ = s.write_all(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUser-Ag");
                }
                n += 1;
                let due = t + Duration::from_secs_f64(n as f64 / per_s as f64);
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
            }
            n
        })
    }

    /// Pages that open the WebSocket and never read; each replaced when the server closes it.
    pub fn stalled_pages(
        web: SocketAddr,
        n: usize,
        stop: Arc<AtomicBool>,
    ) -> std::thread::JoinHandle<u64> {
        std::thread::spawn(move || {
            let mut open: Vec<TcpStream> = Vec::new();
            let mut opened = 0;
            while !stop.load(Ordering::SeqCst) {
                // A closed page reads as end of file at once (it never reads otherwise).
                open.retain(|s| {
                    let _ = s.set_nonblocking(true);
                    let mut b = [0u8; 1];
                    !matches!(s.peek(&mut b), Ok(0))
                });
                while open.len() < n {
                    let Ok(mut s) = TcpStream::connect(web) else {
                        break;
                    };
                    let req = format!(
                        "GET /ws HTTP/1.1\r\nHost: {web}\r\nUpgrade: websocket\r\nConnection: \
                         Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\
                         Sec-WebSocket-Version: 13\r\n\r\n"
                    );
                    let _ = s.write_all(req.as_bytes());
                    let mut b = [0u8; 12];
                    let _ = s.set_read_timeout(Some(Duration::from_secs(5)));
                    if s.read_exact(&mut b).is_ok() && &b[9..12] == b"101" {
                        opened += 1;
                        open.push(s);
                    } else {
                        std::thread::sleep(Duration::from_millis(100));
                        break;
                    }
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            opened
        })
    }

    /// Puts `payloads` in turn on `key`, `per_s` a second, until stopped; how many.
    pub fn flood(
        s: zenoh::Session,
        key: String,
        payloads: Vec<Vec<u8>>,
        per_s: f64,
        stop: Arc<AtomicBool>,
    ) -> std::thread::JoinHandle<u64> {
        std::thread::spawn(move || {
            let publisher = s.declare_publisher(key).wait().unwrap();
            let t = Instant::now();
            let mut n = 0u64;
            while !stop.load(Ordering::SeqCst) {
                let _ = publisher
                    .put(payloads[n as usize % payloads.len()].clone())
                    .wait();
                n += 1;
                let due = t + Duration::from_secs_f64(n as f64 / per_s);
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
            }
            n
        })
    }

    /// Malformed queries to `key`, `per_s` a second (the replies are not waited for).
    pub fn query_flood(
        s: zenoh::Session,
        key: String,
        payloads: Vec<Vec<u8>>,
        per_s: f64,
        stop: Arc<AtomicBool>,
    ) -> std::thread::JoinHandle<u64> {
        std::thread::spawn(move || {
            let t = Instant::now();
            let mut n = 0u64;
            while !stop.load(Ordering::SeqCst) {
                let _ = s
                    .get(&key)
                    .payload(payloads[n as usize % payloads.len()].clone())
                    .callback(|_| {})
                    .timeout(Duration::from_secs(2))
                    .wait();
                n += 1;
                let due = t + Duration::from_secs_f64(n as f64 / per_s);
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
            }
            n
        })
    }
}

/// One of the attacks; each runs on threads of its own until `stop`, and returns what it sent.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Attack {
    /// 40 connections sending their head a byte every 200 ms, replaced as they are closed, and
    /// 200 connections a second that send half a head and close.
    Slowloris,
    /// 6 pages that never read, fed valid joint states padded to 60 kB, 280 a second.
    Stalled,
    /// Malformed JSON: 2,000 a second on each subscriber, 1,000 reach queries a second.
    Json,
    /// Valid observations of the body, 500 a second (each is learnt from).
    Observations,
}

fn launch(
    a: Attack,
    server: &attacks::Server,
    prefix: &str,
    flag: &std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> Vec<(&'static str, std::thread::JoinHandle<u64>)> {
    use attacks::*;
    let stop = || flag.clone();
    match a {
        Attack::Slowloris => {
            let mut v: Vec<_> = slowloris(server.web, 40, stop())
                .into_iter()
                .map(|h| ("slowloris connections", h))
                .collect();
            v.push(("half heads", half_heads(server.web, 200, stop())));
            v
        }
        Attack::Stalled => {
            let padded = format!(
                "{{\"name\": [\"torso_pitch\"],{}\"position_rad\": [0.0]}}",
                " ".repeat(60_000)
            );
            vec![
                ("stalled pages", stalled_pages(server.web, 6, stop())),
                (
                    "padded joint states",
                    flood(
                        server.session(),
                        format!("{prefix}/joint_states"),
                        vec![padded.into_bytes()],
                        280.0,
                        stop(),
                    ),
                ),
            ]
        }
        Attack::Json => {
            let malformed: Vec<Vec<u8>> = [
                "{\"name\": [\"x\"], \"position_rad\": [",
                "{{{{{{{{{{{{{{{{{{{{",
                "[1e999, NaN]",
                "{\"joints\": \"not numbers\", \"seen_m\": 3}",
            ]
            .iter()
            .map(|s| s.as_bytes().to_vec())
            .collect();
            let s = server.session();
            let key = |k: &str| format!("{prefix}/{k}");
            vec![
                (
                    "malformed joint states",
                    flood(
                        s.clone(),
                        key("joint_states"),
                        malformed.clone(),
                        2000.0,
                        stop(),
                    ),
                ),
                (
                    "malformed observations",
                    flood(
                        s.clone(),
                        key("observations"),
                        malformed.clone(),
                        2000.0,
                        stop(),
                    ),
                ),
                (
                    "malformed reaches",
                    query_flood(s, key("reach"), malformed, 1000.0, stop()),
                ),
            ]
        }
        Attack::Observations => {
            use bodyschema::kinematics::Chain;
            use bodyschema::observe::{babble_seen, camera::Camera, real_body::RealBody};
            let model = bodyschema::kinematics::builtin::load("icub").unwrap();
            let chain = Chain::named(model, "right_arm_torso")
                .unwrap()
                .with_points(&["r_palm"])
                .unwrap();
            let seen =
                babble_seen(&RealBody::nominal(&chain), &Camera::perfect(), 200, 8, None).unwrap();
            let observations: Vec<Vec<u8>> = (0..seen.data.len())
                .map(|i| {
                    let x = seen.data.positions_of(i);
                    serde_json::to_vec(&serde_json::json!({
                        "joints": seen.data.joints_of(i), "seen_m": [[x[0], x[1], x[2]]]
                    }))
                    .unwrap()
                })
                .collect();
            vec![(
                "valid observations",
                flood(
                    server.session(),
                    format!("{prefix}/observations"),
                    observations,
                    500.0,
                    stop(),
                ),
            )]
        }
    }
}

/// What one loaded phase measured.
#[derive(Debug)]
struct Phase {
    /// Good queries beside one core spun by [`attacks::burn_a_core`]: the baseline.
    busy_p99_ms: f64,
    loaded_p99_ms: f64,
    busy_p50_ms: f64,
    loaded_p50_ms: f64,
    queries: usize,
    rss_max_mb: f64,
    /// Cores the server and this process (the clients and attackers) used while measured.
    server_cores: f64,
    attacker_cores: f64,
    sent: Vec<(&'static str, u64)>,
    /// Every good query's latency (ms, sorted), beside the busy core and under attack.
    busy_ms: Vec<f64>,
    loaded_ms: Vec<f64>,
}

/// Good queries for `seconds` beside one busy core, then the same under `attacks` (after 2 s for
/// them to build up), sampling the server's RSS. The ratio of the two is what the hostile traffic
/// does beyond its CPU cost: on a quiet machine a truly quiet p99 is a fraction of a millisecond,
/// and any extra core's worth of work triples it.
fn phase(
    server: &attacks::Server,
    client: &zenoh::Session,
    prefix: &str,
    good: &[Vec<u8>],
    attacks: &[Attack],
    seconds: f64,
) -> Phase {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    let busy = {
        let stop = Arc::new(AtomicBool::new(false));
        let burner = attacks::burn_a_core(stop.clone());
        let lat = attacks::good_queries(client, prefix, good, seconds);
        stop.store(true, Ordering::SeqCst);
        burner.join().unwrap();
        lat
    };
    let stop = Arc::new(AtomicBool::new(false));
    let running: Vec<_> = attacks
        .iter()
        .flat_map(|a| launch(*a, server, prefix, &stop))
        .collect();
    let mut rss_max = server.rss_mb();
    let t = std::time::Instant::now();
    while t.elapsed() < Duration::from_secs(2) {
        rss_max = rss_max.max(server.rss_mb());
        std::thread::sleep(Duration::from_millis(100));
    }
    let sampler = {
        let stop = stop.clone();
        let pid = server.child.id();
        std::thread::spawn(move || {
            let mut max = 0.0f64;
            while !stop.load(Ordering::SeqCst) {
                max = max.max(attacks::rss_mb(pid));
                std::thread::sleep(Duration::from_millis(100));
            }
            max
        })
    };
    let pid = server.child.id().to_string();
    let (s0, a0, t0) = (
        attacks::cpu_s(&pid),
        attacks::cpu_s("self"),
        std::time::Instant::now(),
    );
    let loaded = attacks::good_queries(client, prefix, good, seconds);
    let took = t0.elapsed().as_secs_f64();
    let server_cores = (attacks::cpu_s(&pid) - s0) / took;
    let attacker_cores = (attacks::cpu_s("self") - a0) / took;
    stop.store(true, Ordering::SeqCst);
    let mut sent: Vec<(&'static str, u64)> = Vec::new();
    for (what, h) in running {
        let n = h.join().unwrap();
        match sent.iter_mut().find(|(w, _)| *w == what) {
            Some((_, m)) => *m += n,
            None => sent.push((what, n)),
        }
    }
    let rss_max = rss_max.max(sampler.join().unwrap());
    Phase {
        busy_p99_ms: attacks::p99(&busy),
        loaded_p99_ms: attacks::p99(&loaded),
        busy_p50_ms: busy[busy.len() / 2],
        loaded_p50_ms: loaded[loaded.len() / 2],
        queries: loaded.len(),
        rss_max_mb: rss_max,
        server_cores,
        attacker_cores,
        sent,
        busy_ms: busy,
        loaded_ms: loaded,
    }
}

#[test]
fn good_queries_stay_fast_while_the_web_server_and_subscribers_are_attacked() {
    let _alone = ALONE.lock().unwrap_or_else(|p| p.into_inner());
    let server = attacks::Server::start();
    let prefix = "bodyschema/icub";
    let client = server.session();
    let t = std::time::Instant::now();
    while bodyschema::service::bench::query(&client, &format!("{prefix}/info"), &[]).is_err() {
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "the service never answered"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let good: Vec<Vec<u8>> = (0..20)
        .map(|i| {
            let y = 100.0 + 4.0 * i as f64;
            serde_json::to_vec(&serde_json::json!({ "targets": { "r_palm": [-300.0, y, 20.0] } }))
                .unwrap()
        })
        .collect();
    attacks::good_queries(&client, prefix, &good, 1.0);
    let quiet_p99 = attacks::p99(&attacks::good_queries(&client, prefix, &good, 2.0));
    let rss_quiet = server.rss_mb();
    let all = [
        Attack::Slowloris,
        Attack::Stalled,
        Attack::Json,
        Attack::Observations,
    ];
    // BODYSCHEMA_LOAD_EACH=1 also measures each attack alone first (for the figures).
    if std::env::var_os("BODYSCHEMA_LOAD_EACH").is_some() {
        for a in all {
            let p = phase(&server, &client, prefix, &good, &[a], 4.0);
            eprintln!("{p:?}");
        }
    }
    // Three rounds of busy then attacked, each round's two phases side by side: the machine's
    // other load moves both alike. The rounds pooled must hold the goal; every round a looser
    // bound.
    let rounds: Vec<Phase> = (0..3)
        .map(|_| phase(&server, &client, prefix, &good, &all, 4.0))
        .collect();
    let after = attacks::p99(&attacks::good_queries(&client, prefix, &good, 3.0));
    let log_bytes = server.log_bytes.load(std::sync::atomic::Ordering::Relaxed);
    let ratios: Vec<f64> = rounds
        .iter()
        .map(|p| p.loaded_p99_ms / p.busy_p99_ms)
        .collect();
    for p in &rounds {
        eprintln!(
            "good reach p99: quiet {quiet_p99:.2} ms, beside a busy core {:.2} ms, under every attack {:.2} ms ({:.1}x; {} queries); \
             p50 {:.2} / {:.2} ms; server RSS at most {:.0} MB (quiet {rss_quiet:.0} MB); the \
             server used {:.2} cores, the attackers and clients {:.2}; sent {:?}",
            p.busy_p99_ms,
            p.loaded_p99_ms,
            p.loaded_p99_ms / p.busy_p99_ms,
            p.queries,
            p.busy_p50_ms,
            p.loaded_p50_ms,
            p.rss_max_mb,
            p.server_cores,
            p.attacker_cores,
            p.sent,
        );
    }
    eprintln!("after the attacks: p99 {after:.2} ms; {log_bytes} bytes of log");
    let tail = server.log_tail.lock().unwrap().join("\n");
    for p in &rounds {
        // Each attack ran: pages were held open, slow heads replaced, floods sent.
        let sent = |what: &str| p.sent.iter().find(|(w, _)| *w == what).map_or(0, |s| s.1);
        assert!(sent("stalled pages") >= 6, "{p:?}");
        assert!(sent("slowloris connections") > 40, "{p:?}");
        assert!(sent("malformed reaches") > 1000, "{p:?}");
        assert!(sent("valid observations") > 500, "{p:?}");
        // 6 stalled pages hold at most 6 x 1.25 MiB; the bound is that of 32 (the cap).
        assert!(
            p.rss_max_mb < rss_quiet + 64.0,
            "the server's RSS rose from {rss_quiet:.0} MB to {:.0} MB",
            p.rss_max_mb
        );
        // One round's p99 rests on its 15 slowest queries, and one scheduler stall of a few ms
        // on a shared 2-core machine moves it (5.7x seen once in CI, with the other two rounds
        // at 2.3x and 1.7x): this bound catches a round that starves; the pooled rounds are
        // the goal.
        let r = p.loaded_p99_ms / p.busy_p99_ms;
        assert!(
            r < 8.0,
            "a round's good-query p99 rose {r:.1}x under attack: {p:?}"
        );
    }
    // The goal, on every round's queries pooled: a p99 of 4,500 queries rests on its 45
    // slowest, where one round's rests on 15 and one stall moves it.
    let pooled = |f: fn(&Phase) -> &Vec<f64>| {
        let mut all: Vec<f64> = rounds.iter().flat_map(|p| f(p).iter().copied()).collect();
        all.sort_by(f64::total_cmp);
        attacks::p99(&all)
    };
    let (busy, loaded) = (pooled(|p| &p.busy_ms), pooled(|p| &p.loaded_ms));
    eprintln!(
        "pooled p99: beside a busy core {busy:.2} ms, under every attack {loaded:.2} ms ({:.1}x; \
         rounds {ratios:.1?})",
        loaded / busy
    );
    assert!(
        loaded < 3.0 * busy,
        "good-query p99 rose {:.1}x under attack ({busy:.2} -> {loaded:.2} ms over the three \
         rounds; rounds {ratios:.1?})",
        loaded / busy
    );
    // Refusals are logged, a few lines a second per cause.
    assert!(log_bytes < 256 << 10, "{log_bytes} bytes of log:\n{tail}");
    drop(server);
}
