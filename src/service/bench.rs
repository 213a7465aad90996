//! Reach queries per second and latency percentiles against a running service, with several
//! concurrent clients, each its own Zenoh session sending one query at a time.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::query::ConsolidationMode;

use super::protocol::ReachRequest;
use crate::{Error, Result};

/// One concurrency level's figures.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BenchRow {
    /// Concurrent clients, each its own Zenoh session with one query in flight.
    pub clients: usize,
    /// Reach queries answered in the measured run (after the warm-up).
    pub queries: usize,
    /// Queries in the measured run that got an error reply or none.
    pub errors: usize,
    /// Length of the measured run (s).
    pub seconds: f64,
    /// Answered queries per second of the measured run.
    pub queries_per_s: f64,
    /// Median latency of an answered query (ms).
    pub p50_ms: f64,
    /// 90th-percentile latency of an answered query (ms).
    pub p90_ms: f64,
    /// 99th-percentile latency of an answered query (ms).
    pub p99_ms: f64,
    /// Latency of the slowest answered query (ms).
    pub max_ms: f64,
}

/// Runs `clients` clients for `seconds` (after `warmup` s), each cycling through `targets`.
pub fn run_level(
    config: &zenoh::Config,
    prefix: &str,
    targets: &[BTreeMap<String, [f64; 3]>],
    clients: usize,
    seconds: f64,
    warmup: f64,
) -> Result<BenchRow> {
    if targets.is_empty() || clients == 0 {
        return Err(Error::Invalid("bench: no targets or no clients".into()));
    }
    let payloads: Vec<Vec<u8>> = targets
        .iter()
        .map(|t| {
            serde_json::to_vec(&ReachRequest {
                targets: t.clone(),
                torso: None,
                start_rad: None,
                tau_s: None,
                restarts: None,
                tolerance_mm: None,
                tolerance_deg: None,
                trajectory: None,
                execute: None,
                id: None,
                orientation: None,
            })
            .expect("a request serialises")
        })
        .collect();
    let key = format!("{prefix}/reach");
    let sessions = connect_clients(config, prefix, clients)?;
    let start = Instant::now() + Duration::from_secs_f64(warmup);
    let end = start + Duration::from_secs_f64(seconds);
    let results: Vec<(Vec<f64>, usize)> = std::thread::scope(|sc| {
        let handles: Vec<_> = sessions
            .iter()
            .enumerate()
            .map(|(c, s)| {
                let payloads = &payloads;
                let key = &key;
                sc.spawn(move || {
                    let mut lat = Vec::new();
                    let mut errors = 0;
                    let mut i = c * 7919;
                    loop {
                        let t = Instant::now();
                        if t >= end {
                            break;
                        }
                        let ok = query(s, key, &payloads[i % payloads.len()]).is_ok();
                        let dt = t.elapsed().as_secs_f64() * 1e3;
                        if t >= start {
                            if ok {
                                lat.push(dt);
                            } else {
                                errors += 1;
                            }
                        }
                        i += 1;
                    }
                    (lat, errors)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("bench client"))
            .collect()
    });
    for s in sessions {
        let _ = s.close().wait();
    }
    let errors = results.iter().map(|r| r.1).sum();
    let mut lat: Vec<f64> = results.into_iter().flat_map(|r| r.0).collect();
    lat.sort_by(f64::total_cmp);
    let pct = |p: f64| percentile(&lat, p);
    Ok(BenchRow {
        clients,
        queries: lat.len(),
        errors,
        seconds,
        queries_per_s: lat.len() as f64 / seconds,
        p50_ms: pct(0.5),
        p90_ms: pct(0.9),
        p99_ms: pct(0.99),
        max_ms: pct(1.0),
    })
}

/// Opens `n` client sessions and waits until each sees the service (`<prefix>/info` answers).
fn connect_clients(config: &zenoh::Config, prefix: &str, n: usize) -> Result<Vec<zenoh::Session>> {
    let sessions = (0..n)
        .map(|_| {
            zenoh::open(config.clone())
                .wait()
                .map_err(|e| Error::Invalid(format!("bench client session: {e}")))
        })
        .collect::<Result<Vec<_>>>()?;
    for s in &sessions {
        let deadline = Instant::now() + Duration::from_secs(10);
        while query(s, &format!("{prefix}/info"), &[]).is_err() {
            if Instant::now() > deadline {
                return Err(Error::Invalid(format!(
                    "bench: no service answers on {prefix}/info"
                )));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    Ok(sessions)
}

/// One query: the first reply's payload, or why there is none.
pub fn query(
    session: &zenoh::Session,
    key: &str,
    payload: &[u8],
) -> std::result::Result<Vec<u8>, String> {
    let replies = session
        .get(key)
        .payload(payload.to_vec())
        .consolidation(ConsolidationMode::None)
        .timeout(Duration::from_secs(10))
        .wait()
        .map_err(|e| e.to_string())?;
    let reply = replies.recv().map_err(|_| "no reply".to_string())?;
    match reply.result() {
        Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
        Err(e) => Err(e.payload().try_to_string().unwrap_or_default().into_owned()),
    }
}

/// A hostile variant of a valid request: truncated, bytes flipped, a number swapped for a
/// hostile value (1e300, NaN, deep nesting, ...), or a huge array.
pub fn hostile_request(r: &mut impl rand::Rng, good: &[u8]) -> Vec<u8> {
    use rand::RngExt;
    let hostile_values = [
        "1e300",
        "-1e308",
        "1e999",
        "NaN",
        "Infinity",
        "null",
        "true",
        "\"x\"",
        "[]",
        "{}",
        "[[[[[[[[[[[[[[[[]]]]]]]]]]]]]]]]",
        "-0",
        "18446744073709551616",
        "1.5",
    ];
    let mut b = good.to_vec();
    match r.random_range(0..4) {
        0 => b.truncate(r.random_range(0..b.len())),
        1 => {
            for _ in 0..r.random_range(1..4) {
                let i = r.random_range(0..b.len());
                b[i] = r.random();
            }
        }
        2 => {
            // Replace a number with a hostile value.
            let s = String::from_utf8(b).unwrap();
            let starts: Vec<usize> = s
                .char_indices()
                .filter(|(i, ch)| {
                    (ch.is_ascii_digit() || *ch == '-') && s[..*i].ends_with(['[', ',', ':', ' '])
                })
                .map(|(i, _)| i)
                .collect();
            let i = starts[r.random_range(0..starts.len())];
            let end = s[i..].find([',', ']', '}']).map_or(s.len(), |k| i + k);
            let v = hostile_values[r.random_range(0..hostile_values.len())];
            b = format!("{}{v}{}", &s[..i], &s[end..]).into_bytes();
        }
        _ => {
            // A huge array of targets.
            b = format!(
                "{{\"targets\": {{\"r_palm\": [{}]}}}}",
                vec!["1"; r.random_range(4..20_000)].join(",")
            )
            .into_bytes();
        }
    }
    b
}

/// What a run of hostile requests got back.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct HostileRow {
    /// Hostile requests sent.
    pub requests: usize,
    /// Valid after all (a mutation can leave a request valid) and answered.
    pub answered: usize,
    /// Refused with an error reply naming a field.
    pub refused: usize,
    /// No reply within the timeout, or a reply that is not an error reply.
    pub unanswered: usize,
    /// A good request was answered after all of them.
    pub still_serving: bool,
    /// Time to send the hostile requests and collect their replies (s).
    pub seconds: f64,
}

/// Sends `n` hostile variants of `good` (a valid reach request) to reach, imagine and fk from
/// `clients` sessions, then one good request.
pub fn run_hostile(
    config: &zenoh::Config,
    prefix: &str,
    good: &[u8],
    n: usize,
    clients: usize,
) -> Result<HostileRow> {
    use rand::{RngExt, SeedableRng};
    let clients = clients.max(1);
    let sessions = connect_clients(config, prefix, clients)?;
    let t0 = Instant::now();
    let counts: Vec<[usize; 3]> = std::thread::scope(|sc| {
        let hs: Vec<_> = sessions
            .iter()
            .enumerate()
            .map(|(c, s)| {
                sc.spawn(move || {
                    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(1000 + c as u64);
                    let mut k = [0usize; 3];
                    for _ in (c..n).step_by(clients) {
                        let body = hostile_request(&mut r, good);
                        let kind = ["reach", "imagine", "fk"][r.random_range(0..3)];
                        match query(s, &format!("{prefix}/{kind}"), &body) {
                            Ok(_) => k[0] += 1,
                            Err(e) => {
                                match serde_json::from_str::<super::protocol::ErrorReply>(&e) {
                                    Ok(er) if !er.field.is_empty() => k[1] += 1,
                                    _ => k[2] += 1,
                                }
                            }
                        }
                    }
                    k
                })
            })
            .collect();
        hs.into_iter()
            .map(|h| h.join().expect("hostile client"))
            .collect()
    });
    let seconds = t0.elapsed().as_secs_f64();
    let still_serving = query(&sessions[0], &format!("{prefix}/reach"), good).is_ok();
    for s in sessions {
        let _ = s.close().wait();
    }
    let sum = |i: usize| counts.iter().map(|k| k[i]).sum();
    Ok(HostileRow {
        requests: n,
        answered: sum(0),
        refused: sum(1),
        unanswered: sum(2),
        still_serving,
        seconds,
    })
}

/// Heavy queries of a mixed load: each may run for 50–200 ms (unreachable goals with 100
/// restarts, an imagination over every chain, a 90 s motion sampled into its reply).
pub fn heavy_requests(point: &str) -> Vec<(&'static str, Vec<u8>)> {
    let far = serde_json::json!({ point: [-3000.0, 200.0, 100.0] });
    [
        (
            "reach",
            serde_json::json!({ "targets": far, "restarts": 100 }),
        ),
        (
            "imagine",
            serde_json::json!({ "target_mm": [-3000.0, 200.0, 100.0], "restarts": 100 }),
        ),
        (
            "reach",
            serde_json::json!({ "targets": far, "tau_s": 90.0, "trajectory": true }),
        ),
        (
            "reach",
            serde_json::json!({ "targets": far, "tau_s": 60.0, "execute": true }),
        ),
    ]
    .into_iter()
    .map(|(k, v)| (k, serde_json::to_vec(&v).expect("a request serialises")))
    .collect()
}

/// What a mixed load got back.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MixedRow {
    /// The whole run: the load, then the wait until a good query is fast again (s).
    pub seconds: f64,
    /// Good reach queries sent one at a time by one client, and their latency.
    pub good: usize,
    /// Good queries that got an error reply or none.
    pub good_errors: usize,
    /// Median latency of an answered good query (ms).
    pub good_p50_ms: f64,
    /// 99th-percentile latency of an answered good query (ms).
    pub good_p99_ms: f64,
    /// Latency of the slowest answered good query (ms).
    pub good_max_ms: f64,
    /// Heavy queries fired in bursts (without waiting for the replies).
    pub heavy_sent: usize,
    /// Heavy queries answered with a result.
    pub heavy_answered: usize,
    /// Cut off by the service's deadline (an error reply on the field `deadline`).
    pub heavy_cut: usize,
    /// Refused on another field (a reply too large, busy).
    pub heavy_refused: usize,
    /// No reply within the client's timeout.
    pub heavy_unanswered: usize,
    /// Slowest reply to a heavy query, from its sending (ms).
    pub heavy_max_ms: f64,
    /// From the end of the load until a good query was answered again within 5 ms (ms).
    pub idle_after_ms: f64,
}

/// For `seconds`, one client sends good `reach` queries (cycling through `good`) one at a time
/// while `heavy_clients` clients each fire bursts of `burst` heavy queries without waiting and
/// then collect the replies (with a 10 s timeout, as a client that gives up).
pub fn run_mixed(
    config: &zenoh::Config,
    prefix: &str,
    good: &[Vec<u8>],
    heavy: &[(&str, Vec<u8>)],
    heavy_clients: usize,
    burst: usize,
    seconds: f64,
) -> Result<MixedRow> {
    if good.is_empty() || heavy.is_empty() {
        return Err(Error::Invalid(
            "mixed load: no good or no heavy queries".into(),
        ));
    }
    let sessions = connect_clients(config, prefix, heavy_clients + 1)?;
    let reach = format!("{prefix}/reach");
    let t0 = Instant::now();
    let end = t0 + Duration::from_secs_f64(seconds);
    let (lat, good_errors, heavy_counts) = std::thread::scope(|sc| {
        let good_client = {
            let s = &sessions[0];
            let reach = &reach;
            sc.spawn(move || {
                let mut lat = Vec::new();
                let mut errors = 0;
                let mut i = 0;
                while Instant::now() < end {
                    let t = Instant::now();
                    match query(s, reach, &good[i % good.len()]) {
                        Ok(_) => lat.push(t.elapsed().as_secs_f64() * 1e3),
                        Err(_) => errors += 1,
                    }
                    i += 1;
                    std::thread::sleep(Duration::from_millis(2));
                }
                (lat, errors)
            })
        };
        let heavy_handles: Vec<_> = sessions[1..]
            .iter()
            .enumerate()
            .map(|(c, s)| {
                sc.spawn(move || {
                    let mut k = [0usize; 5];
                    let mut slowest = 0.0f64;
                    let mut i = c;
                    while Instant::now() < end {
                        let sent = Instant::now();
                        let pending: Vec<_> = (0..burst)
                            .map(|_| {
                                let (kind, body) = &heavy[i % heavy.len()];
                                i += 1;
                                s.get(format!("{prefix}/{kind}"))
                                    .payload(body.clone())
                                    .consolidation(ConsolidationMode::None)
                                    .timeout(Duration::from_secs(10))
                                    .wait()
                            })
                            .collect();
                        k[0] += burst;
                        // A query that could not be sent counts as unanswered.
                        for p in pending {
                            match p.map_err(|_| ()).and_then(|p| p.recv().map_err(|_| ())) {
                                Ok(reply) => {
                                    slowest = slowest.max(sent.elapsed().as_secs_f64() * 1e3);
                                    match reply.result() {
                                        Ok(_) => k[1] += 1,
                                        Err(e) => {
                                            let text = e.payload().try_to_string();
                                            let field = text
                                                .ok()
                                                .and_then(|t| {
                                                    serde_json::from_str::<
                                                        super::protocol::ErrorReply,
                                                    >(
                                                        &t
                                                    )
                                                    .ok()
                                                })
                                                .map(|e| e.field);
                                            match field.as_deref() {
                                                Some("deadline") => k[2] += 1,
                                                Some(_) => k[3] += 1,
                                                None => k[4] += 1,
                                            }
                                        }
                                    }
                                }
                                Err(_) => k[4] += 1,
                            }
                        }
                    }
                    (k, slowest)
                })
            })
            .collect();
        let (lat, errors) = good_client.join().expect("good client");
        let heavy: Vec<([usize; 5], f64)> = heavy_handles
            .into_iter()
            .map(|h| h.join().expect("heavy client"))
            .collect();
        (lat, errors, heavy)
    });
    let load_end = Instant::now();
    let idle_after_ms = loop {
        let t = Instant::now();
        let ok = query(&sessions[0], &reach, &good[0]).is_ok();
        if ok && t.elapsed() < Duration::from_millis(5) {
            break t.duration_since(load_end).as_secs_f64() * 1e3;
        }
        if load_end.elapsed() > Duration::from_secs(60) {
            break f64::INFINITY;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let seconds = t0.elapsed().as_secs_f64();
    for s in sessions {
        let _ = s.close().wait();
    }
    let mut lat = lat;
    lat.sort_by(f64::total_cmp);
    let pct = |p: f64| percentile(&lat, p);
    let sum = |i: usize| heavy_counts.iter().map(|(k, _)| k[i]).sum();
    Ok(MixedRow {
        seconds,
        good: lat.len(),
        good_errors,
        good_p50_ms: pct(0.5),
        good_p99_ms: pct(0.99),
        good_max_ms: pct(1.0),
        heavy_sent: sum(0),
        heavy_answered: sum(1),
        heavy_cut: sum(2),
        heavy_refused: sum(3),
        heavy_unanswered: sum(4),
        heavy_max_ms: heavy_counts.iter().map(|(_, m)| *m).fold(0.0, f64::max),
        idle_after_ms,
    })
}

/// The `p` quantile (0 … 1) of sorted values, NaN when there are none.
fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        f64::NAN
    } else {
        sorted[((sorted.len() - 1) as f64 * p).round() as usize]
    }
}

/// What a fleet answered one client's callers ([`run_fleet`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FleetRow {
    /// Instances alive at the start.
    pub instances: usize,
    /// Concurrent callers.
    pub callers: usize,
    /// Queries asked.
    pub asked: usize,
    /// Queries that got no answer within the client's deadline.
    pub unanswered: usize,
    /// Answered queries a second, over the run.
    pub per_second: f64,
    /// Median latency (ms) of the answered queries.
    pub p50_ms: f64,
    /// 99th percentile latency (ms) of the answered queries.
    pub p99_ms: f64,
    /// 99th percentile latency (ms) of those that started more than a second from the kill
    /// (the failover's second left out); `None` when every query started within it.
    pub p99_outside_failover_ms: Option<f64>,
    /// Queries each instance answered, by id.
    pub per_instance: BTreeMap<String, usize>,
    /// Queries that went to a second instance or more.
    pub retried: usize,
}

/// One query of a fleet run: when it started, its latency (s), the instance that answered
/// (None when none did) and the instances asked.
type Asked = (Instant, f64, Option<String>, usize);

/// `queries` `fk` queries from `callers` threads through `client`, each caller in its turn;
/// `kill` runs once when `kill_after` queries have been answered (a fleet losing an instance).
pub fn run_fleet(
    client: &super::client::Client,
    callers: usize,
    queries: usize,
    kill_after: Option<(usize, Box<dyn FnOnce() + Send>)>,
) -> FleetRow {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let instances = client.instances().len();
    let started = Instant::now();
    let answered = AtomicUsize::new(0);
    let (at, kill) = match kill_after {
        Some((n, f)) => (n, Some(f)),
        None => (usize::MAX, None),
    };
    let kill = Mutex::new(kill);
    let killed_at: Mutex<Option<Instant>> = Mutex::new(None);
    let next = AtomicUsize::new(0);
    let runs: Vec<Vec<Asked>> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..callers.max(1))
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    while next.fetch_add(1, Ordering::Relaxed) < queries {
                        let t0 = Instant::now();
                        let a = client.ask("fk", b"{}", true);
                        let dt = t0.elapsed().as_secs_f64();
                        match a {
                            Ok(a) => {
                                mine.push((t0, dt, Some(a.instance), a.attempts));
                                if answered.fetch_add(1, Ordering::Relaxed) + 1 == at
                                    && let Some(f) = kill.lock().expect("kill lock").take()
                                {
                                    *killed_at.lock().expect("kill lock") = Some(Instant::now());
                                    f();
                                }
                            }
                            Err(_) => mine.push((t0, dt, None, 0)),
                        }
                    }
                    mine
                })
            })
            .collect();
        workers
            .into_iter()
            .map(|w| w.join().expect("a caller"))
            .collect()
    });
    let wall = started.elapsed().as_secs_f64();
    let all: Vec<_> = runs.into_iter().flatten().collect();
    let killed_at = *killed_at.lock().expect("kill lock");
    let mut per_instance = BTreeMap::new();
    let mut lat = Vec::new();
    let mut outside = Vec::new();
    let (mut unanswered, mut retried) = (0, 0);
    for (t0, dt, who, attempts) in &all {
        let Some(who) = who else {
            unanswered += 1;
            continue;
        };
        *per_instance.entry(who.clone()).or_insert(0) += 1;
        retried += usize::from(*attempts > 1);
        lat.push(dt * 1e3);
        let near = killed_at.is_some_and(|k| {
            let apart = if *t0 > k { *t0 - k } else { k - *t0 };
            apart < Duration::from_secs(1)
        });
        if !near {
            outside.push(dt * 1e3);
        }
    }
    let pct = |v: &mut Vec<f64>, p: f64| {
        if v.is_empty() {
            return f64::NAN;
        }
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * p).round() as usize]
    };
    FleetRow {
        instances,
        callers: callers.max(1),
        asked: all.len(),
        unanswered,
        per_second: (all.len() - unanswered) as f64 / wall,
        p50_ms: pct(&mut lat, 0.5),
        p99_ms: pct(&mut lat, 0.99),
        p99_outside_failover_ms: (!outside.is_empty()).then(|| pct(&mut outside, 0.99)),
        per_instance,
        retried,
    }
}
