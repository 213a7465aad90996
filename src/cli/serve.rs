//! `bodyschema serve`: the motor-control service over Zenoh; `bodyschema bench-service`: its
//! throughput and latency with 1, 4 and 16 concurrent clients.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

use anyhow::Context;
use bodyschema::body::{Arms, ArmsSpec};
use bodyschema::kinematics::Chain;
use bodyschema::service::Engine;
use bodyschema::service::bench;
use bodyschema::service::server::{Service, ServiceConfig, zenoh_config};

#[derive(clap::Args, Debug, Clone)]
pub struct BodyArgs {
    /// The body served (default the iCub's arms and torso).
    #[command(flatten)]
    pub body: super::robot::BodyArgs,
    /// Take pose goals (a reach's `orientation`) on the chain's first point: the description
    /// gets markers 0.1 m along its axes; a schema must have learnt them. One chain only.
    #[arg(long)]
    pub pose_goals: bool,
}

#[derive(clap::Args, Debug, Clone)]
pub struct ZenohArgs {
    /// A Zenoh configuration file (JSON5); the options below are applied on top.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Endpoints to listen on (comma-separated), e.g. tcp/0.0.0.0:7447.
    #[arg(long, value_name = "ENDPOINT", value_delimiter = ',')]
    pub listen: Vec<String>,
    /// Endpoints to connect to (routers or peers), e.g. tcp/192.168.1.10:7447.
    #[arg(long, value_name = "ENDPOINT", value_delimiter = ',')]
    pub connect: Vec<String>,
    /// Switch multicast scouting off (peers are then found only through --connect).
    #[arg(long)]
    pub no_multicast: bool,
    /// peer (the default: links to other peers and routers) or client (one link, to a router
    /// given with --connect, which routes everything; it reconnects when the router comes back).
    #[arg(long, value_name = "MODE", value_parser = ["peer", "client"])]
    pub mode: Option<String>,
}

impl ZenohArgs {
    /// The Zenoh configuration these options give.
    pub fn config(&self) -> anyhow::Result<zenoh::Config> {
        let mut c = zenoh_config(
            self.zenoh_config.as_deref(),
            &self.listen,
            &self.connect,
            !self.no_multicast,
        )?;
        if let Some(m) = &self.mode {
            if m == "client" && self.connect.is_empty() && self.zenoh_config.is_none() {
                anyhow::bail!("--mode client needs --connect ENDPOINT (a router)");
            }
            c.insert_json5("mode", &format!("{m:?}"))
                .map_err(|e| anyhow::anyhow!("zenoh mode {m}: {e}"))?;
        }
        Ok(c)
    }
}

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub body: BodyArgs,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Key expressions' prefix (default bodyschema/<robot>).
    #[arg(long, value_name = "KEY")]
    pub prefix: Option<String>,
    /// Rate of the trajectory stream (Hz).
    #[arg(long, default_value_t = 100.0)]
    pub rate_hz: f64,
    /// Each query's deadline (ms) from its arrival: work past it is cut off.
    #[arg(long, value_name = "MS", default_value_t = 1000)]
    pub deadline_ms: u64,
    /// Largest reply (bytes): a larger one (a long trajectory) is refused naming its size.
    #[arg(long, value_name = "BYTES", default_value_t = 4 << 20)]
    pub max_reply_bytes: usize,
    /// Write the protocol's JSON Schema to FILE and exit.
    #[arg(long, value_name = "FILE")]
    pub write_schema: Option<PathBuf>,
    /// Also serve the live 3D page at http://ADDR/ (e.g. 127.0.0.1:8080, or a bare port, which
    /// listens on 127.0.0.1; port 0 picks one): the robot moves with the trajectory stream and
    /// the joint states, over a WebSocket.
    #[arg(long, value_name = "ADDR")]
    pub web: Option<String>,
    /// Let pages from this origin (http://host:port, https://host, or null) use the live page's
    /// WebSocket, beside the page's own; repeatable. Others get 403.
    #[arg(long, value_name = "ORIGIN", requires = "web")]
    pub web_allow_origin: Vec<String>,
    /// Answer requests that reach the live page by this name (host or host:port), beside its
    /// address and localhost; repeatable. Others get 403 (DNS rebinding).
    #[arg(long, value_name = "HOST", requires = "web")]
    pub web_allow_host: Vec<String>,
    #[command(flatten)]
    pub meshes: super::robot::MeshArgs,
    #[command(flatten)]
    pub trust: TrustArgs,
    /// Keep the followed schema's versions in DIR (made if missing): each one saved
    /// atomically as observations move it, the latest restored at start, any kept one restored
    /// by a rollback query. Needs a kinematic-chain schema.
    #[arg(long, value_name = "DIR")]
    pub versions: Option<PathBuf>,
    /// Versions kept in --versions DIR (older ones are removed).
    #[arg(long, value_name = "N", default_value_t = bodyschema::service::versions::KEEP, requires = "versions")]
    pub keep_versions: usize,
}

/// Mutual TLS and access control (docs/service.md, "Trust").
#[derive(clap::Args, Debug, Clone, Default)]
pub struct TrustArgs {
    /// The certificate authority (PEM) that signs every peer let in: admits only peers with a
    /// certificate it signed (mutual TLS), on tls/ endpoints only; needs --tls-cert, --tls-key
    /// and --writers.
    #[arg(long, value_name = "PEM", requires_all = ["tls_cert", "tls_key", "writers"])]
    pub tls_root_ca: Option<PathBuf>,
    /// This instance's certificate (PEM), shown on the links it listens on and opens.
    #[arg(long, value_name = "PEM", requires = "tls_root_ca")]
    pub tls_cert: Option<PathBuf>,
    /// This instance's private key (PEM).
    #[arg(long, value_name = "PEM", requires = "tls_root_ca")]
    pub tls_key: Option<PathBuf>,
    /// Certificate common names that may change the body: publish joint states and
    /// observations, and execute motions (the robot's sensors, the fleet's instances).
    #[arg(
        long,
        value_name = "CN",
        value_delimiter = ',',
        requires = "tls_root_ca"
    )]
    pub writers: Vec<String>,
    /// Certificate common names that may only query (reach, imagine, fk, info, schema,
    /// next_looks, predicted_error) and follow the trajectory stream.
    #[arg(
        long,
        value_name = "CN",
        value_delimiter = ',',
        requires = "tls_root_ca"
    )]
    pub readers: Vec<String>,
}

impl TrustArgs {
    pub fn trust(&self) -> Option<bodyschema::service::server::Trust> {
        let (Some(root_ca), Some(certificate), Some(private_key)) =
            (&self.tls_root_ca, &self.tls_cert, &self.tls_key)
        else {
            return None;
        };
        Some(bodyschema::service::server::Trust {
            tls: bodyschema::service::server::Tls {
                root_ca: root_ca.clone(),
                certificate: certificate.clone(),
                private_key: private_key.clone(),
            },
            writers: self.writers.clone(),
            readers: self.readers.clone(),
        })
    }
}

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    #[command(flatten)]
    pub body: BodyArgs,
    /// Concurrent clients per run (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "1,4,16")]
    pub clients: Vec<usize>,
    /// Measured seconds per run (after one second of warm-up).
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// Loopback endpoint of the service started for the benchmark.
    #[arg(long, default_value = "tcp/127.0.0.1:7461")]
    pub endpoint: String,
    /// Benchmark a service already running at this endpoint instead (with --prefix).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Option<String>,
    #[arg(long, value_name = "KEY")]
    pub prefix: Option<String>,
    /// Also send this many hostile requests (truncated, corrupted, NaN/inf, huge arrays, 1e300)
    /// and check that every one gets an error reply and the service still answers.
    #[arg(long, default_value_t = 0)]
    pub hostile: usize,
    /// Also run a mixed load for this many seconds: one client's good reaches while 2 clients
    /// fire bursts of heavy queries (100 restarts, imaginations, long motions) without waiting.
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
    pub mixed: f64,
    /// Heavy queries each heavy client fires at once in the mixed load.
    #[arg(long, value_name = "N", default_value_t = 32, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub burst: u64,
    /// The service's query deadline (ms) in this benchmark.
    #[arg(long, value_name = "MS", default_value_t = 1000)]
    pub deadline_ms: u64,
    /// Write the results (Markdown and JSON) into this folder.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Benchmark a fleet instead: for each count (comma-separated, 1 to 16), that many `serve`
    /// processes of the body on loopback and the library's client spreading fk queries over
    /// them; then three with one SIGKILLed mid-run.
    #[arg(long, value_name = "COUNTS", value_delimiter = ',')]
    pub fleet: Vec<usize>,
    /// Queries per fleet run.
    #[arg(long, value_name = "N", default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub fleet_queries: u64,
}

/// The engine of the body the flags name: the iCub's arms and torso unless a chain is named,
/// else one chain with every point it names, with the hand's markers for pose goals.
pub fn engine(b: &BodyArgs) -> anyhow::Result<Engine> {
    let mut spec = b.body.spec()?;
    let icub_arms = b.body.robot().icub_arms();
    if b.pose_goals {
        if icub_arms {
            anyhow::bail!("--pose-goals: name one chain of the iCub (--chain right_arm_torso)");
        }
        spec.pose_goals_m = Some(0.1);
    }
    if icub_arms {
        spec.arms = Some(ArmsSpec {
            arms: Arms::Both,
            torso: true,
        });
    } else {
        spec.every_chain_point = true;
    }
    Ok(Engine::new(spec.builder())?)
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if let Some(f) = &a.write_schema {
        bodyschema::io::write_atomic(f, bodyschema::service::protocol::json_schema().as_bytes())?;
        eprintln!("JSON Schema: {}", f.display());
        return Ok(());
    }
    a.meshes.only_with(a.web.is_some(), "--web")?;
    let mut engine = engine(&a.body)?;
    if let Some(dir) = &a.versions {
        if a.keep_versions == 0 {
            anyhow::bail!("--keep-versions 0: keep at least 1");
        }
        let v = bodyschema::service::versions::Versions::open(dir, engine.robot())?
            .keeping(a.keep_versions);
        eprintln!("versions: {}", engine.keep_versions(v)?);
    }
    let mut cfg = ServiceConfig::new(a.zenoh.config()?);
    cfg.prefix = a.prefix.clone();
    cfg.trajectory_rate_hz = a.rate_hz;
    cfg.deadline = Duration::from_millis(a.deadline_ms);
    cfg.max_reply_bytes = a.max_reply_bytes;
    cfg.trust = a.trust.trust();
    let cfg_trust = cfg.trust.clone();
    let (tx, rx) = mpsc::channel();
    ctrlc::set_handler(move || {
        let _ = tx.send(());
    })
    .context("installing the SIGINT/SIGTERM handler")?;
    let service = Service::start(engine, cfg)?;
    let web = match &a.web {
        Some(addr) => {
            let (model, visuals) = a.body.body.robot().view_model(&a.meshes)?;
            let page = bodyschema::service::web::live_page(&model, visuals.as_ref(), &service)?;
            let cfg = bodyschema::service::web::WebConfig {
                allow_origins: a.web_allow_origin.clone(),
                allow_hosts: a.web_allow_host.clone(),
                log: Some(std::sync::Arc::new(|line: &str| eprintln!("{line}"))),
                ..Default::default()
            };
            let w =
                bodyschema::service::web::WebServer::start_with(addr, page, service.tap(), cfg)?;
            eprintln!("web: http://{}/", w.local_addr());
            Some(w)
        }
        None => None,
    };
    let p = service.prefix().to_string();
    eprintln!(
        "serving {} ({} joints) as instance {} on {p}/{{reach,imagine,fk,info,schema,\
         next_looks,predicted_error,execute,versions,rollback}}, subscribed to \
         {p}/{{joint_states,observations}}, publishing {p}/trajectory at {} Hz{}; Ctrl-C stops",
        service.engine().robot(),
        service.engine().joints().len(),
        service.instance(),
        a.rate_hz,
        match &cfg_trust {
            Some(t) => format!(
                "; mutual TLS, writers {}, readers {}",
                t.writers.join(","),
                if t.readers.is_empty() {
                    "none".into()
                } else {
                    t.readers.join(",")
                }
            ),
            None => String::new(),
        }
    );
    rx.recv().ok();
    eprintln!("stopping: finishing the queries in flight");
    drop(web);
    let r = service.shutdown(Duration::from_secs(5));
    eprintln!(
        "stopped: {} answered, {} rejected, {} cut off by their deadline, {} replies too large, \
         {} on the heavy lane, {} cancelled, {} busy, {} abandoned",
        r.stats.answered,
        r.stats.rejected,
        r.stats.cut,
        r.stats.too_large,
        r.stats.heavy,
        r.stats.cancelled,
        r.stats.busy,
        r.abandoned
    );
    Ok(())
}

/// Reachable iCub right-palm targets (FK of random in-limit postures in the Table 3 box), or the
/// first point of a chain robot.
fn bench_targets(engine: &Engine, b: &BodyArgs) -> anyhow::Result<Vec<BTreeMap<String, [f64; 3]>>> {
    let info = engine.info("");
    let point = info
        .points
        .first()
        .context("the body has no point")?
        .clone();
    let robot = b.body.robot();
    let is_icub = robot.icub_arms();
    let chain = if is_icub {
        Chain::named(robot.model()?, "right_arm_torso")?
    } else {
        robot.chain()?
    };
    let cfg = bodyschema::tasks::experiments::reach::ReachReportConfig::icub();
    let data = bodyschema::babble::babble(
        &chain,
        &bodyschema::babble::BabbleParams {
            samples: 500,
            seed: 5,
            noise_mm: 0.0,
            workspace: if is_icub { Some(cfg.aabb()?) } else { None },
            max_draws_per_sample: 100_000,
            ranges: None,
        },
    )?;
    Ok((0..data.len())
        .map(|i| {
            let x = data.positions_of(i);
            BTreeMap::from([(point.clone(), [x[0] * 1e3, x[1] * 1e3, x[2] * 1e3])])
        })
        .collect())
}

/// The service to benchmark: the one at `--connect`, or one started here on `--endpoint`; its
/// endpoint and prefix.
fn bench_service(
    a: &BenchArgs,
    engine: Engine,
) -> anyhow::Result<(Option<Service>, String, String)> {
    Ok(match &a.connect {
        Some(ep) => {
            let prefix = a
                .prefix
                .clone()
                .unwrap_or_else(|| format!("bodyschema/{}", engine.robot()));
            (None, ep.clone(), prefix)
        }
        None => {
            let zc = zenoh_config(None, std::slice::from_ref(&a.endpoint), &[], false)?;
            let mut cfg = ServiceConfig::new(zc);
            cfg.prefix = a.prefix.clone();
            cfg.deadline = Duration::from_millis(a.deadline_ms);
            let s = Service::start(engine, cfg)?;
            let p = s.prefix().to_string();
            (Some(s), a.endpoint.clone(), p)
        }
    })
}

/// What the benchmark measured, for its report.
struct Measured {
    targets: usize,
    rows: Vec<bench::BenchRow>,
    hostile: Option<bench::HostileRow>,
    mixed: Option<bench::MixedRow>,
    /// The service's own counts, where it ran here.
    report: Option<bodyschema::service::protocol::QueryStats>,
}

/// A hostile run's counts in words.
fn hostile_counts(h: &bench::HostileRow) -> String {
    format!(
        "{} sent in {:.1} s: {} answered (the mutation left them valid), {} refused with an \
         error reply naming the field, {} unanswered; a good request afterwards was {}",
        h.requests,
        h.seconds,
        h.answered,
        h.refused,
        h.unanswered,
        if h.still_serving {
            "answered"
        } else {
            "NOT answered"
        }
    )
}

/// `--hostile N`: that many hostile requests, then a good one.
fn bench_hostile(
    a: &BenchArgs,
    client: &zenoh::Config,
    prefix: &str,
    targets: &[BTreeMap<String, [f64; 3]>],
) -> anyhow::Result<Option<bench::HostileRow>> {
    if a.hostile == 0 {
        return Ok(None);
    }
    let good = serde_json::to_vec(&serde_json::json!({
        "targets": targets[0], "restarts": 2
    }))?;
    let h = bench::run_hostile(client, prefix, &good, a.hostile, 4)?;
    eprintln!("hostile requests: {}", hostile_counts(&h));
    Ok(Some(h))
}

/// `--mixed SECONDS`: good reaches under bursts of heavy queries.
fn bench_mixed(
    a: &BenchArgs,
    client: &zenoh::Config,
    prefix: &str,
    targets: &[BTreeMap<String, [f64; 3]>],
) -> anyhow::Result<Option<bench::MixedRow>> {
    if a.mixed <= 0.0 {
        return Ok(None);
    }
    if !(a.mixed.is_finite() && a.mixed <= 3600.0) {
        anyhow::bail!(
            "--mixed {}: give seconds in (0, 3600]",
            bodyschema::io::shown(a.mixed)
        );
    }
    let point = targets[0]
        .keys()
        .next()
        .context("a target names its point")?;
    let good: Vec<Vec<u8>> = targets
        .iter()
        .map(|t| serde_json::to_vec(&serde_json::json!({ "targets": t })))
        .collect::<Result<_, _>>()?;
    let m = bench::run_mixed(
        client,
        prefix,
        &good,
        &bench::heavy_requests(point),
        2,
        a.burst as usize,
        a.mixed,
    )?;
    eprintln!(
        "mixed load, {:.1} s: good reaches' p99 {:.3} ms; {} of {} heavy queries cut off by \
         the deadline, {} unanswered (the table has the rest)",
        m.seconds, m.good_p99_ms, m.heavy_cut, m.heavy_sent, m.heavy_unanswered
    );
    Ok(Some(m))
}

pub fn bench(a: BenchArgs) -> anyhow::Result<()> {
    if !a.fleet.is_empty() {
        return super::fleet::bench(&a);
    }
    let engine = engine(&a.body)?;
    let targets = bench_targets(&engine, &a.body)?;
    let (service, connect, prefix) = bench_service(&a, engine)?;
    let client = zenoh_config(None, &[], std::slice::from_ref(&connect), false)?;
    let mut rows = Vec::new();
    for &c in &a.clients {
        let r = bench::run_level(&client, &prefix, &targets, c, a.seconds, 1.0)?;
        eprintln!(
            "{:>3} clients: {:>8.0} reach queries/s, p50 {:.3} ms, p90 {:.3} ms, p99 {:.3} ms, max {:.3} ms ({} errors)",
            r.clients, r.queries_per_s, r.p50_ms, r.p90_ms, r.p99_ms, r.max_ms, r.errors
        );
        rows.push(r);
    }
    let hostile = bench_hostile(&a, &client, &prefix, &targets)?;
    let mixed = bench_mixed(&a, &client, &prefix, &targets)?;
    let m = Measured {
        targets: targets.len(),
        rows,
        hostile,
        mixed,
        report: service.map(|s| s.shutdown(Duration::from_secs(2)).stats),
    };
    let md = bench_markdown(&a, &m);
    match &a.out {
        Some(dir) => {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            bodyschema::io::write_atomic(&dir.join("bench.md"), md.as_bytes())?;
            bodyschema::io::write_atomic(
                &dir.join("bench.json"),
                serde_json::to_string_pretty(&serde_json::json!({
                    "levels": m.rows, "hostile": m.hostile, "mixed": m.mixed
                }))?
                .as_bytes(),
            )?;
            eprintln!("results: {}", dir.join("bench.md").display());
        }
        None => print!("{md}"),
    }
    Ok(())
}

/// The benchmark's report in Markdown: the levels' table, the hostile run and the mixed load.
fn bench_markdown(a: &BenchArgs, m: &Measured) -> String {
    let mut md = String::from("# Service benchmark: reach queries over Zenoh on loopback\n\n");
    md += &format!(
        "Command: `{}`\n\nEach client is its own Zenoh session (TCP loopback, peer mode) sending one \
         reach query at a time, cycling through {} reachable right-palm targets; service and \
         clients share this machine's {} cores. Latency is from sending the query to the first \
         reply.\n\n",
        super::command_line(),
        m.targets,
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    );
    md += "| clients | queries | errors | queries/s | p50 (ms) | p90 (ms) | p99 (ms) | max (ms) |\n|---|---|---|---|---|---|---|---|\n";
    for r in &m.rows {
        md += &format!(
            "| {} | {} | {} | {:.0} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
            r.clients, r.queries, r.errors, r.queries_per_s, r.p50_ms, r.p90_ms, r.p99_ms, r.max_ms
        );
    }
    if let Some(h) = &m.hostile {
        md += &format!(
            "\nHostile requests (truncated or corrupted JSON, numbers replaced by 1e300, NaN, \
             1e999, deep nesting; arrays of up to 20,000 values), from 4 clients to reach, imagine \
             and fk: {}.{}\n",
            hostile_counts(h),
            match &m.report {
                Some(r) => format!(" Panics caught in the service: {}.", r.panics),
                None => String::new(),
            }
        );
    }
    if let Some(x) = &m.mixed {
        md += &mixed_markdown(a, x, m.report.as_ref());
    }
    md += "\nGoals: p50 ≤ 1 ms; ≥ 5,000 reach queries/s with 16 clients on 2 cores.\n";
    md
}

/// The mixed load's paragraph and table, with the service's own counts where it ran here.
fn mixed_markdown(
    a: &BenchArgs,
    m: &bench::MixedRow,
    report: Option<&bodyschema::service::protocol::QueryStats>,
) -> String {
    let mut md = format!(
        "\nMixed load for {:.1} s: one client sends good reaches one at a time (2 ms apart) \
         while 2 clients fire bursts of {} heavy queries each without waiting (unreachable \
         goals with 100 restarts, imaginations with 100 restarts, 90 s motions sampled into \
         the reply, 60 s executed motions), then collect the replies. The service's deadline \
         is {} ms.\n\n\
         | good reaches | errors | p50 (ms) | p99 (ms) | max (ms) | heavy sent | answered | \
         cut off | refused | unanswered | slowest heavy (ms) | good again after (ms) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n\
         | {} | {} | {:.3} | {:.3} | {:.3} | {} | {} | {} | {} | {} | {:.0} | {:.1} |\n",
        m.seconds,
        a.burst,
        a.deadline_ms,
        m.good,
        m.good_errors,
        m.good_p50_ms,
        m.good_p99_ms,
        m.good_max_ms,
        m.heavy_sent,
        m.heavy_answered,
        m.heavy_cut,
        m.heavy_refused,
        m.heavy_unanswered,
        m.heavy_max_ms,
        m.idle_after_ms
    );
    if let Some(r) = report {
        md += &format!(
            "\nThe service's own counts: {} answered, {} cut off by the deadline, {} replies \
             too large, {} run on the heavy lane, {} busy.\n",
            r.answered, r.cut, r.too_large, r.heavy, r.busy
        );
    }
    md
}
