//! `bodyschema bench-service --fleet 1,2,4`: fleets of `serve` processes on loopback and the
//! library's client over them: queries a second, latency, each instance's share, and a run
//! with one of three instances SIGKILLed mid-run.

use std::fmt::Write as _;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use bodyschema::service::bench::{FleetRow, run_fleet};
use bodyschema::service::client::{Client, ClientConfig};
use bodyschema::service::server::zenoh_config;

use super::serve::BenchArgs;

/// Most instances one run starts.
const MOST_INSTANCES: usize = 16;

/// One `serve --exact` process; killed when dropped.
struct Instance(Child);

impl Drop for Instance {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_endpoint() -> anyhow::Result<String> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(format!("tcp/127.0.0.1:{}", l.local_addr()?.port()))
}

/// `n` instances under `prefix` and a client connected to every one, once all are alive.
fn fleet(n: usize, prefix: &str) -> anyhow::Result<(Vec<Instance>, Client)> {
    let exe = std::env::current_exe()?;
    let mut instances = Vec::new();
    let mut endpoints = Vec::new();
    for _ in 0..n {
        let ep = free_endpoint()?;
        let child = Command::new(&exe)
            .args(["serve", "--exact", "--no-multicast", "--listen", &ep])
            .args(["--prefix", prefix])
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()?;
        instances.push(Instance(child));
        endpoints.push(ep);
    }
    let mut config = ClientConfig::new(zenoh_config(None, &[], &endpoints, false)?, prefix);
    config.deadline = Duration::from_secs(5);
    config.attempt = Duration::from_millis(250);
    let client = Client::connect(config)?;
    client.wait_for(n, Duration::from_secs(60))?;
    Ok((instances, client))
}

pub fn bench(a: &BenchArgs) -> anyhow::Result<()> {
    if let Some(&n) = a.fleet.iter().find(|&&n| n == 0 || n > MOST_INSTANCES) {
        anyhow::bail!("--fleet: {n} instances; give 1 to {MOST_INSTANCES}");
    }
    let callers = a.clients.iter().copied().max().unwrap_or(4).clamp(1, 64);
    let queries = a.fleet_queries as usize;
    let mut rows = Vec::new();
    for (k, &n) in a.fleet.iter().enumerate() {
        let prefix = format!("bodyschema/fleet-bench-{}-{k}", std::process::id());
        let (_instances, client) = fleet(n, &prefix)?;
        let r = run_fleet(&client, callers, queries, None);
        eprintln!("{}", line(&r));
        rows.push(("", r));
    }
    let prefix = format!("bodyschema/fleet-bench-{}-kill", std::process::id());
    let (mut instances, client) = fleet(3, &prefix)?;
    let victim = instances.remove(0);
    let r = run_fleet(
        &client,
        callers,
        queries,
        Some((queries / 3, Box::new(move || drop(victim)))),
    );
    eprintln!("one killed: {}", line(&r));
    rows.push(("one SIGKILLed after a third", r));
    print!("{}", markdown(&rows, callers));
    Ok(())
}

/// The p99 outside the failover's second, or why there is none.
fn outside(r: &FleetRow) -> String {
    r.p99_outside_failover_ms.map_or_else(
        || "none (every query within a second of the kill; ask more)".into(),
        |v| format!("{v:.3}"),
    )
}

fn line(r: &FleetRow) -> String {
    format!(
        "{} instances, {} callers: {:.0} q/s, p50 {:.3} ms, p99 {:.3} ms ({} ms outside the \
         failover's second), {} of {} unanswered, {} retried, shares {:?}",
        r.instances,
        r.callers,
        r.per_second,
        r.p50_ms,
        r.p99_ms,
        outside(r),
        r.unanswered,
        r.asked,
        r.retried,
        r.per_instance.values().collect::<Vec<_>>()
    )
}

fn markdown(rows: &[(&str, FleetRow)], callers: usize) -> String {
    let mut md = String::from(
        "| instances | run | queries/s | p50 ms | p99 ms | p99 outside failover ms | \
         unanswered | retried | shares (min–max of mean) |\n|---|---|---:|---:|---:|---:|---:|---:|---|\n",
    );
    for (what, r) in rows {
        let answered: usize = r.per_instance.values().sum();
        let mean = answered as f64 / r.per_instance.len().max(1) as f64;
        let (lo, hi) = r
            .per_instance
            .values()
            .fold((usize::MAX, 0), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        let _ = writeln!(
            md,
            "| {} | {} | {:.0} | {:.3} | {:.3} | {} | {} of {} | {} | {:.1}–{:.1} % |",
            r.instances,
            if what.is_empty() { "all alive" } else { what },
            r.per_second,
            r.p50_ms,
            r.p99_ms,
            outside(r),
            r.unanswered,
            r.asked,
            r.retried,
            100.0 * lo as f64 / mean,
            100.0 * hi as f64 / mean,
        );
    }
    let _ = writeln!(
        md,
        "\n{callers} callers in one client, fk queries on the iCub's exact arms and torso; each \
         instance a `serve --exact` process on loopback."
    );
    md
}
