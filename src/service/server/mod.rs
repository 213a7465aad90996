//! The Zenoh side: a session with the queryables `<prefix>/{reach,imagine,fk,info,schema}`, the
//! subscriber `<prefix>/joint_states` and the publisher `<prefix>/trajectory`. Queries are
//! answered on rayon's pool (all cores); a panic in a request becomes an error reply.
//!
//! One of a fleet: each instance also answers on `<prefix>/instances/<id>/<kind>`, its own
//! keys, and holds the liveliness token `<prefix>/instances/<id>` while it runs, so that a
//! client ([`super::client`]) knows which instances are alive and spreads its queries over them.
//!
//! - `queries`: a query's lanes, deadline, answer and error replies;
//! - `streams`: the trajectory stream, the watchers' taps and the inbox of observations.

mod queries;
mod replicas;
mod streams;

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::query::{Query, Queryable};

use super::engine::Engine;
use super::protocol::*;
use crate::{Error, Result};

use queries::*;
use replicas::*;
use streams::*;

/// The key chunk under the prefix that holds each instance's own keys and liveliness token.
pub const INSTANCES: &str = "instances";

/// The shortest time between two batches of observations followed: at most 50 rebuilds of the
/// bodies a second, however fast observations come.
const FOLLOW_PERIOD: std::time::Duration = std::time::Duration::from_millis(20);

/// How the service runs.
#[derive(Debug, Clone)]
pub struct ServiceConfig {
    /// The Zenoh session's configuration ([`zenoh_config`] builds one).
    pub zenoh: zenoh::Config,
    /// Key expressions' prefix; default `bodyschema/<robot>`.
    pub prefix: Option<String>,
    /// Rate of the trajectory stream and of returned trajectories (Hz).
    pub trajectory_rate_hz: f64,
    /// Queries waiting or running at once; more get a "busy" error reply. Each holds at most
    /// [`MAX_REQUEST_BYTES`], so this bounds the memory of a burst.
    pub max_in_flight: usize,
    /// Each query's deadline from its arrival: one still waiting then is answered "cut off"
    /// without running, and a running one stops within a few relaxation steps.
    pub deadline: Duration,
    /// Largest reply; a larger one (a long trajectory of many joints) is refused on `reply`.
    pub max_reply_bytes: usize,
    /// Queries whose work may exceed this many relaxation steps ([`Engine::reach_work`]) run on
    /// a lane of their own, so that light queries never wait behind them.
    pub heavy_steps: usize,
    /// Threads of the heavy lane; the light lane is rayon's global pool.
    pub heavy_threads: usize,
    /// Admit only peers with certificates, and let only writers change the body
    /// ([`Trust`]): `zenoh` then gets TLS and access control, and motions are executed only
    /// through `<prefix>/execute` (a reach with `execute: true` is refused).
    pub trust: Option<Trust>,
}

impl ServiceConfig {
    /// The service on `zenoh` with the default bounds: trajectories at 100 Hz, 4096 queries in
    /// flight, a 1 s deadline, replies of at most 4 MiB, the heavy lane from 500 steps on half the
    /// cores.
    pub fn new(zenoh: zenoh::Config) -> ServiceConfig {
        ServiceConfig {
            zenoh,
            prefix: None,
            trajectory_rate_hz: 100.0,
            max_in_flight: 4096,
            deadline: Duration::from_secs(1),
            max_reply_bytes: 4 << 20,
            heavy_steps: 500,
            heavy_threads: std::thread::available_parallelism().map_or(1, |n| (n.get() / 2).max(1)),
            trust: None,
        }
    }
}

pub use crate::zenoh_config::{Tls, Trust, zenoh_config};

use crate::zenoh_config::zerr;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Reach,
    Imagine,
    Fk,
    Info,
    Schema,
    NextLooks,
    PredictedError,
    /// A reach whose motion is executed (streamed on `.../trajectory`).
    Execute,
    Versions,
    Rollback,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Reach => "reach",
            Kind::Imagine => "imagine",
            Kind::Fk => "fk",
            Kind::Info => "info",
            Kind::Schema => "schema",
            Kind::NextLooks => "next_looks",
            Kind::PredictedError => "predicted_error",
            Kind::Execute => "execute",
            Kind::Versions => "versions",
            Kind::Rollback => "rollback",
        }
    }
}

/// A message the service sent or accepted, for a watcher in this process (the web page's bridge).
#[derive(Debug, Clone)]
pub struct Tap {
    /// `trajectory` (a sample the service published) or `joint_states` (one it accepted).
    pub topic: &'static str,
    /// The message's JSON, as on the Zenoh key.
    pub payload: Arc<[u8]>,
}

struct Shared {
    engine: Engine,
    /// This instance's id in the fleet: its Zenoh session's id.
    instance: String,
    /// Running with [`Trust`]: motions are executed only on `<prefix>/execute`.
    trusted: bool,
    /// The fleet's live instances, when versions are kept: the leader alone absorbs
    /// observations.
    peers: Peers,
    /// Motions executed by id.
    executed: Executed,
    inbox: Inbox,
    taps: Arc<Taps>,
    prefix: String,
    stopping: AtomicBool,
    in_flight: AtomicUsize,
    max_in_flight: usize,
    motions: AtomicU64,
    stream: Mutex<mpsc::Sender<Motion>>,
    deadline: Duration,
    max_reply_bytes: usize,
    heavy_steps: usize,
    heavy_lane: rayon::ThreadPool,
    answered: AtomicU64,
    rejected: AtomicU64,
    cut: AtomicU64,
    too_large: AtomicU64,
    heavy: AtomicU64,
    cancelled: AtomicU64,
    busy: AtomicU64,
    panics: AtomicU64,
}

impl Shared {
    fn stats(&self) -> QueryStats {
        let n = |c: &AtomicU64| c.load(Ordering::Relaxed);
        QueryStats {
            deadline_ms: self.deadline.as_millis() as u64,
            max_reply_bytes: self.max_reply_bytes as u64,
            heavy_steps: self.heavy_steps as u64,
            answered: n(&self.answered),
            rejected: n(&self.rejected),
            cut: n(&self.cut),
            too_large: n(&self.too_large),
            heavy: n(&self.heavy),
            cancelled: n(&self.cancelled),
            busy: n(&self.busy),
            panics: n(&self.panics),
        }
    }
}

/// A running service. [`Service::shutdown`] stops it cleanly; dropping it does too.
pub struct Service {
    shared: Arc<Shared>,
    session: Option<zenoh::Session>,
    queryables: Vec<Queryable<()>>,
    alive: Option<zenoh::liveliness::LivelinessToken>,
    subscriber: Option<Subscriber<()>>,
    observations: Option<Subscriber<()>>,
    streamer: Option<std::thread::JoinHandle<()>>,
    follower: Option<std::thread::JoinHandle<()>>,
    replication: Option<Replication>,
}

/// What a shutdown did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShutdownReport {
    /// The bounds the service ran under and its query counts at shutdown.
    pub stats: QueryStats,
    /// Queries still running when the grace period ended (their replies may be lost).
    pub abandoned: usize,
}

impl Service {
    /// Opens the session and declares everything; returns once the service answers.
    pub fn start(mut engine: Engine, config: ServiceConfig) -> Result<Service> {
        if !(config.trajectory_rate_hz.is_finite()
            && config.trajectory_rate_hz > 0.0
            && config.trajectory_rate_hz <= 10_000.0)
        {
            return Err(Error::Invalid(format!(
                "trajectory rate {} Hz is not in (0, 10000] Hz",
                crate::io::shown(config.trajectory_rate_hz)
            )));
        }
        engine.trajectory_rate_hz = config.trajectory_rate_hz;
        if config.deadline.is_zero() || config.deadline > Duration::from_secs(3600) {
            return Err(Error::Invalid(format!(
                "query deadline {:?} is not in (0, 3600] s",
                config.deadline
            )));
        }
        if config.max_reply_bytes < 4096 {
            return Err(Error::Invalid(format!(
                "largest reply {} bytes: give at least 4096",
                config.max_reply_bytes
            )));
        }
        let heavy_lane = rayon::ThreadPoolBuilder::new()
            .num_threads(config.heavy_threads.max(1))
            .thread_name(|i| format!("bodyschema-heavy-{i}"))
            .start_handler(|_| lower_priority())
            .build()
            .map_err(|e| Error::Invalid(format!("heavy lane: {e}")))?;
        let prefix = config
            .prefix
            .clone()
            .unwrap_or_else(|| format!("bodyschema/{}", engine.robot()));
        check_prefix(&prefix)?;
        let mut zenoh = config.zenoh;
        if let Some(t) = &config.trust {
            t.apply(&mut zenoh, &prefix)?;
        }
        let session = zenoh::open(zenoh).wait().map_err(zerr("session"))?;
        let instance = session.zid().to_string();
        let publisher = session
            .declare_publisher(format!("{prefix}/trajectory"))
            .encoding(Encoding::APPLICATION_JSON)
            .wait()
            .map_err(zerr("trajectory publisher"))?;
        let (tx, rx) = mpsc::channel();
        let taps = Arc::new(Taps::default());
        let shared = Arc::new(Shared {
            engine,
            instance: instance.clone(),
            inbox: Inbox::default(),
            taps: taps.clone(),
            prefix: prefix.clone(),
            trusted: config.trust.is_some(),
            peers: Peers::default(),
            executed: Executed::default(),
            stopping: AtomicBool::new(false),
            in_flight: AtomicUsize::new(0),
            max_in_flight: config.max_in_flight.max(1),
            motions: AtomicU64::new(0),
            stream: Mutex::new(tx),
            deadline: config.deadline,
            max_reply_bytes: config.max_reply_bytes,
            heavy_steps: config.heavy_steps,
            heavy_lane,
            answered: AtomicU64::new(0),
            rejected: AtomicU64::new(0),
            cut: AtomicU64::new(0),
            too_large: AtomicU64::new(0),
            heavy: AtomicU64::new(0),
            cancelled: AtomicU64::new(0),
            busy: AtomicU64::new(0),
            panics: AtomicU64::new(0),
        });
        let names = shared.engine.joints().to_vec();
        let streamer = std::thread::Builder::new()
            .name("bodyschema-trajectory".into())
            .spawn(move || stream_motions(rx, publisher, names, &taps))
            .map_err(|e| Error::Invalid(format!("trajectory thread: {e}")))?;
        let queryables = declare_queries(&session, &shared)?;
        let sh = shared.clone();
        let subscriber = session
            .declare_subscriber(format!("{prefix}/joint_states"))
            .callback(move |sample| {
                // A bad joint state is counted and reported by `info`; the posture is kept.
                let payload = sample.payload().to_bytes();
                if let Ok(read) = sh.engine.joint_states(&payload) {
                    sh.taps.send_joint_states(&payload, &read);
                }
            })
            .wait()
            .map_err(zerr("joint_states subscriber"))?;
        let replication = match shared.engine.version() {
            Some(_) => Some(replicate(&session, &shared)?),
            None => None,
        };
        let follower = spawn_follower(&shared, &session, replication.is_some())?;
        let sh = shared.clone();
        let observations = session
            .declare_subscriber(format!("{prefix}/observations"))
            .callback(move |sample| {
                let payload = sample.payload();
                if payload.len() > MAX_REQUEST_BYTES {
                    // Refused by its size alone, without holding it.
                    let _ = sh.engine.observe(&payload.to_bytes());
                } else {
                    sh.inbox.push(payload.to_bytes().into_owned());
                }
            })
            .wait()
            .map_err(|e| {
                // The follower would wait for ever.
                shared.inbox.close();
                zerr("observations subscriber")(e)
            })?;
        // Declared last: an instance is announced alive once it answers.
        let alive = session
            .liveliness()
            .declare_token(format!("{prefix}/{INSTANCES}/{instance}"))
            .wait()
            .map_err(zerr("liveliness token"))?;
        Ok(Service {
            shared,
            session: Some(session),
            queryables,
            alive: Some(alive),
            subscriber: Some(subscriber),
            observations: Some(observations),
            streamer: Some(streamer),
            follower: Some(follower),
            replication,
        })
    }

    /// The key expressions' prefix (`bodyschema/<robot>` unless configured).
    pub fn prefix(&self) -> &str {
        &self.shared.prefix
    }

    /// This instance's id in the fleet (its Zenoh session's id): it answers on
    /// `<prefix>/instances/<id>/<kind>` too.
    pub fn instance(&self) -> &str {
        &self.shared.instance
    }

    /// Every trajectory sample the service publishes and every joint state it accepts from now
    /// on, as JSON, until the receiver is dropped. A receiver more than 1,024 messages behind
    /// misses the newest until it catches up.
    pub fn tap(&self) -> mpsc::Receiver<Tap> {
        let (tx, rx) = mpsc::sync_channel(TAP_QUEUE);
        self.shared.taps.0.lock().expect("taps lock").push(tx);
        rx
    }

    /// The engine that answers the queries.
    pub fn engine(&self) -> &Engine {
        &self.shared.engine
    }

    /// The bounds on a query and the counts so far.
    pub fn stats(&self) -> QueryStats {
        self.shared.stats()
    }

    /// Stops taking queries (new ones get a "cancelled" error reply), lets the running ones
    /// finish for up to `grace`, ends the trajectory stream and closes the session.
    pub fn shutdown(mut self, grace: Duration) -> ShutdownReport {
        self.stop(grace)
    }

    fn stop(&mut self, grace: Duration) -> ShutdownReport {
        self.shared.stopping.store(true, Ordering::SeqCst);
        // Clients stop choosing this instance before it stops answering.
        if let Some(t) = self.alive.take() {
            let _ = t.undeclare().wait();
        }
        let until = Instant::now() + grace;
        while self.shared.in_flight.load(Ordering::SeqCst) > 0 && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(2));
        }
        let abandoned = self.shared.in_flight.load(Ordering::SeqCst);
        for q in self.queryables.drain(..) {
            let _ = q.undeclare().wait();
        }
        if let Some(s) = self.subscriber.take() {
            let _ = s.undeclare().wait();
        }
        if let Some(s) = self.observations.take() {
            let _ = s.undeclare().wait();
        }
        self.shared.inbox.close();
        if let Some(t) = self.follower.take() {
            let _ = t.join();
        }
        self.replication = None;
        // Closing the channel ends the streamer (after it marks a running motion cancelled).
        let (dead, _) = mpsc::channel();
        *self.shared.stream.lock().expect("stream lock") = dead;
        if let Some(t) = self.streamer.take() {
            let _ = t.join();
        }
        if let Some(s) = self.session.take() {
            let _ = s.close().wait();
        }
        ShutdownReport {
            stats: self.stats(),
            abandoned,
        }
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        if self.session.is_some() {
            self.stop(Duration::from_secs(2));
        }
    }
}

/// Lowers the calling thread's scheduling priority (Linux: a nice value of 10 for this thread
/// alone), so that light queries take the cores first when the heavy lane, the follower of
/// observations or the web server have work too.
pub(crate) fn lower_priority() {
    set_nice(10);
}

/// Puts the calling thread in Linux's idle class (SCHED_IDLE): it runs on cores nothing else
/// wants, and any woken thread of the normal class takes the core from it at once. On a machine
/// busy all the time it still gets a small share (weight 3 against a normal thread's 1,024), so
/// its work is slowed, never stopped. Where the class is refused, a nice value of 19.
pub(crate) fn idle_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: the parameter is a valid sched_param on the stack; 0 names this thread.
    let set = unsafe {
        let p = libc::sched_param { sched_priority: 0 };
        libc::sched_setscheduler(0, libc::SCHED_IDLE, &p) == 0
    };
    #[cfg(not(target_os = "linux"))]
    let set = false;
    if !set {
        set_nice(19);
    }
}

fn set_nice(nice: i32) {
    #[cfg(target_os = "linux")]
    // SAFETY: gettid and setpriority take no pointers; a failure leaves the priority as it was.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, nice);
    }
    #[cfg(not(target_os = "linux"))]
    let _ = nice;
}

/// The thread that follows the body from the observations in the inbox, a batch at a time; in
/// a fleet that keeps versions, only while this instance leads (it then publishes each version).
fn spawn_follower(
    shared: &Arc<Shared>,
    session: &zenoh::Session,
    versioned: bool,
) -> Result<std::thread::JoinHandle<()>> {
    let (sh, publisher) = (shared.clone(), session.clone());
    std::thread::Builder::new()
        .name("bodyschema-follow".into())
        .spawn(move || {
            // Queries come first: following the body waits for idle cores. At nice 10 its
            // batches (2-3 ms of rebuilding, 50 a second) tripled good queries' p99.
            idle_priority();
            let (mut published, mut held) = (0, Held::default());
            while let Some(mut batch) = sh.inbox.take() {
                let started = std::time::Instant::now();
                if versioned && !sh.peers.leads(&sh.instance) {
                    // The leader absorbs them; its versions come here. They are held until one
                    // does, in case the leader dies first.
                    sh.engine.left_to_leader(batch.len());
                    held.hold(batch, sh.engine.version().map_or(0, |v| v.seq));
                    continue;
                }
                // Newly leading: what the last leader may not have absorbed comes first.
                batch = held.take_before(batch);
                // A bad observation is counted and reported by `schema`; the schema is kept.
                let _ = sh.engine.observe_all(batch.iter().map(Vec::as_slice));
                if versioned {
                    publish(&sh, &publisher, &mut published);
                }
                // Each batch rebuilds the bodies once: under a flood, what arrives in the
                // meantime waits for the next batch instead of costing a rebuild each.
                std::thread::sleep(FOLLOW_PERIOD.saturating_sub(started.elapsed()));
            }
        })
        .map_err(|e| Error::Invalid(format!("observations thread: {e}")))
}

/// Every query's queryables: on the shared key and on this instance's own.
fn declare_queries(session: &zenoh::Session, shared: &Arc<Shared>) -> Result<Vec<Queryable<()>>> {
    let (prefix, instance) = (&shared.prefix, &shared.instance);
    let mut queryables = Vec::new();
    for kind in [
        Kind::Reach,
        Kind::Imagine,
        Kind::Fk,
        Kind::Info,
        Kind::Schema,
        Kind::NextLooks,
        Kind::PredictedError,
        Kind::Execute,
        Kind::Versions,
        Kind::Rollback,
    ] {
        for key in [
            format!("{prefix}/{}", kind.name()),
            format!("{prefix}/{INSTANCES}/{instance}/{}", kind.name()),
        ] {
            let sh = shared.clone();
            let q = session
                .declare_queryable(key)
                .callback(move |query| dispatch(&sh, kind, query))
                .wait()
                .map_err(zerr("queryable"))?;
            queryables.push(q);
        }
    }
    Ok(queryables)
}

/// A prefix names this service's keys alone: plain chunks, no wildcards (`*`, `**`, `$*`) that
/// would declare queryables on other services' keys too.
pub fn check_prefix(prefix: &str) -> Result<()> {
    let bad = |why: &str| Err(Error::Invalid(format!("key prefix '{prefix}': {why}")));
    if prefix.is_empty() || prefix.starts_with('/') || prefix.ends_with('/') {
        return bad("give chunks like robot/lab1, without a leading or trailing '/'");
    }
    if let Some(c) = prefix.chars().find(|c| "*$?#".contains(*c)) {
        return bad(&format!(
            "'{c}' is a wildcard or reserved; a prefix names keys exactly"
        ));
    }
    if prefix.split('/').any(str::is_empty) {
        return bad("an empty chunk ('//')");
    }
    zenoh::key_expr::KeyExpr::try_from(format!("{prefix}/reach"))
        .map(|_| ())
        .map_err(|e| Error::Invalid(format!("key prefix '{prefix}': {e}")))
}
