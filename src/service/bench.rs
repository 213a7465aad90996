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
    pub clients: usize,
    pub queries: usize,
    pub errors: usize,
    pub seconds: f64,
    pub queries_per_s: f64,
    pub p50_ms: f64,
    pub p90_ms: f64,
    pub p99_ms: f64,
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
                trajectory: None,
                execute: None,
            })
            .expect("a request serialises")
        })
        .collect();
    let key = format!("{prefix}/reach");
    let sessions = (0..clients)
        .map(|_| {
            zenoh::open(config.clone())
                .wait()
                .map_err(|e| Error::Invalid(format!("bench client session: {e}")))
        })
        .collect::<Result<Vec<_>>>()?;
    // Wait until every client sees the service.
    for s in &sessions {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            if query(s, &format!("{prefix}/info"), &[]).is_ok() {
                break;
            }
            if Instant::now() > deadline {
                return Err(Error::Invalid(format!(
                    "bench: no service answers on {prefix}/info"
                )));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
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
    let pct = |p: f64| {
        if lat.is_empty() {
            f64::NAN
        } else {
            lat[((lat.len() - 1) as f64 * p).round() as usize]
        }
    };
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
