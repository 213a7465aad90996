//! The Zenoh side: a session with the queryables `<prefix>/{reach,imagine,fk,info}`, the
//! subscriber `<prefix>/joint_states` and the publisher `<prefix>/trajectory`. Queries are
//! answered on rayon's pool (all cores); a panic in a request becomes an error reply.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::query::{Query, Queryable};

use super::engine::Engine;
use super::protocol::*;
use crate::{Error, Result};

/// How the service runs.
#[derive(Debug, Clone)]
pub struct ServiceConfig {
    pub zenoh: zenoh::Config,
    /// Key expressions' prefix; default `bodyschema/<robot>`.
    pub prefix: Option<String>,
    /// Rate of the trajectory stream and of returned trajectories (Hz).
    pub trajectory_rate_hz: f64,
    /// Queries waiting or running at once; more get a "busy" error reply.
    pub max_in_flight: usize,
}

impl ServiceConfig {
    pub fn new(zenoh: zenoh::Config) -> ServiceConfig {
        ServiceConfig {
            zenoh,
            prefix: None,
            trajectory_rate_hz: 100.0,
            max_in_flight: 100_000,
        }
    }
}

/// A Zenoh configuration: peer mode, the given listen and connect endpoints, multicast scouting
/// on or off. `base` (a Zenoh JSON5 configuration file) is read first when given.
pub fn zenoh_config(
    base: Option<&std::path::Path>,
    listen: &[String],
    connect: &[String],
    multicast: bool,
) -> Result<zenoh::Config> {
    let mut c = match base {
        Some(f) => zenoh::Config::from_file(f)
            .map_err(|e| Error::Invalid(format!("zenoh configuration {}: {e}", f.display())))?,
        None => {
            let mut c = zenoh::Config::default();
            c.insert_json5("mode", "\"peer\"").map_err(zerr("mode"))?;
            c
        }
    };
    let list = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
    if !listen.is_empty() {
        c.insert_json5("listen/endpoints", &list(listen))
            .map_err(zerr("listen endpoints"))?;
    }
    if !connect.is_empty() {
        c.insert_json5("connect/endpoints", &list(connect))
            .map_err(zerr("connect endpoints"))?;
    }
    if !multicast {
        c.insert_json5("scouting/multicast/enabled", "false")
            .map_err(zerr("scouting/multicast/enabled"))?;
    }
    Ok(c)
}

fn zerr(what: &'static str) -> impl Fn(zenoh::Error) -> Error {
    move |e| Error::Invalid(format!("zenoh {what}: {e}"))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Reach,
    Imagine,
    Fk,
    Info,
    Schema,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Reach => "reach",
            Kind::Imagine => "imagine",
            Kind::Fk => "fk",
            Kind::Info => "info",
            Kind::Schema => "schema",
        }
    }
}

/// An executed motion for the streamer.
struct Motion {
    id: u64,
    traj: TrajectoryReply,
}

/// Counts since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServiceStats {
    pub answered: u64,
    pub rejected: u64,
    pub cancelled: u64,
    pub busy: u64,
    pub panics: u64,
}

struct Shared {
    engine: Engine,
    prefix: String,
    stopping: AtomicBool,
    in_flight: AtomicUsize,
    max_in_flight: usize,
    motions: AtomicU64,
    stream: Mutex<mpsc::Sender<Motion>>,
    answered: AtomicU64,
    rejected: AtomicU64,
    cancelled: AtomicU64,
    busy: AtomicU64,
    panics: AtomicU64,
}

/// A running service. [`Service::shutdown`] stops it cleanly; dropping it does too.
pub struct Service {
    shared: Arc<Shared>,
    session: Option<zenoh::Session>,
    queryables: Vec<Queryable<()>>,
    subscriber: Option<Subscriber<()>>,
    observations: Option<Subscriber<()>>,
    streamer: Option<std::thread::JoinHandle<()>>,
}

/// What a shutdown did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShutdownReport {
    pub stats: ServiceStats,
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
                config.trajectory_rate_hz
            )));
        }
        engine.trajectory_rate_hz = config.trajectory_rate_hz;
        let prefix = config
            .prefix
            .clone()
            .unwrap_or_else(|| format!("bodyschema/{}", engine.robot()));
        check_prefix(&prefix)?;
        let session = zenoh::open(config.zenoh).wait().map_err(zerr("session"))?;
        let publisher = session
            .declare_publisher(format!("{prefix}/trajectory"))
            .encoding(Encoding::APPLICATION_JSON)
            .wait()
            .map_err(zerr("trajectory publisher"))?;
        let (tx, rx) = mpsc::channel();
        let shared = Arc::new(Shared {
            engine,
            prefix: prefix.clone(),
            stopping: AtomicBool::new(false),
            in_flight: AtomicUsize::new(0),
            max_in_flight: config.max_in_flight.max(1),
            motions: AtomicU64::new(0),
            stream: Mutex::new(tx),
            answered: AtomicU64::new(0),
            rejected: AtomicU64::new(0),
            cancelled: AtomicU64::new(0),
            busy: AtomicU64::new(0),
            panics: AtomicU64::new(0),
        });
        let names = shared.engine.joints().to_vec();
        let streamer = std::thread::Builder::new()
            .name("bodyschema-trajectory".into())
            .spawn(move || stream_motions(rx, publisher, names))
            .map_err(|e| Error::Invalid(format!("trajectory thread: {e}")))?;
        let mut queryables = Vec::new();
        for kind in [
            Kind::Reach,
            Kind::Imagine,
            Kind::Fk,
            Kind::Info,
            Kind::Schema,
        ] {
            let sh = shared.clone();
            let q = session
                .declare_queryable(format!("{prefix}/{}", kind.name()))
                .callback(move |query| dispatch(&sh, kind, query))
                .wait()
                .map_err(zerr("queryable"))?;
            queryables.push(q);
        }
        let sh = shared.clone();
        let subscriber = session
            .declare_subscriber(format!("{prefix}/joint_states"))
            .callback(move |sample| {
                // A bad joint state is counted and reported by `info`; the posture is kept.
                let _ = sh.engine.joint_states(&sample.payload().to_bytes());
            })
            .wait()
            .map_err(zerr("joint_states subscriber"))?;
        let sh = shared.clone();
        let observations = session
            .declare_subscriber(format!("{prefix}/observations"))
            .callback(move |sample| {
                // A bad observation is counted and reported by `schema`; the schema is kept.
                let _ = sh.engine.observe(&sample.payload().to_bytes());
            })
            .wait()
            .map_err(zerr("observations subscriber"))?;
        Ok(Service {
            shared,
            session: Some(session),
            queryables,
            subscriber: Some(subscriber),
            observations: Some(observations),
            streamer: Some(streamer),
        })
    }

    pub fn prefix(&self) -> &str {
        &self.shared.prefix
    }

    pub fn engine(&self) -> &Engine {
        &self.shared.engine
    }

    pub fn stats(&self) -> ServiceStats {
        let s = &self.shared;
        ServiceStats {
            answered: s.answered.load(Ordering::Relaxed),
            rejected: s.rejected.load(Ordering::Relaxed),
            cancelled: s.cancelled.load(Ordering::Relaxed),
            busy: s.busy.load(Ordering::Relaxed),
            panics: s.panics.load(Ordering::Relaxed),
        }
    }

    /// Stops taking queries (new ones get a "cancelled" error reply), lets the running ones
    /// finish for up to `grace`, ends the trajectory stream and closes the session.
    pub fn shutdown(mut self, grace: Duration) -> ShutdownReport {
        self.stop(grace)
    }

    fn stop(&mut self, grace: Duration) -> ShutdownReport {
        self.shared.stopping.store(true, Ordering::SeqCst);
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

fn dispatch(sh: &Arc<Shared>, kind: Kind, query: Query) {
    if sh.stopping.load(Ordering::SeqCst) {
        return cancel(sh, kind, &query);
    }
    if sh.in_flight.fetch_add(1, Ordering::SeqCst) >= sh.max_in_flight {
        sh.in_flight.fetch_sub(1, Ordering::SeqCst);
        sh.busy.fetch_add(1, Ordering::Relaxed);
        return reply_error(
            &query,
            ErrorReply {
                request: kind.name().into(),
                field: "request".into(),
                message: format!(
                    "busy: {} queries are already waiting; try again",
                    sh.max_in_flight
                ),
                cancelled: false,
            },
        );
    }
    let sh = sh.clone();
    rayon::spawn(move || {
        if sh.stopping.load(Ordering::SeqCst) {
            cancel(&sh, kind, &query);
        } else {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                answer(&sh, kind, &query)
            }));
            if r.is_err() {
                sh.panics.fetch_add(1, Ordering::Relaxed);
                reply_error(
                    &query,
                    ErrorReply {
                        request: kind.name().into(),
                        field: "request".into(),
                        message: "internal error while answering (reported as a bug)".into(),
                        cancelled: false,
                    },
                );
            }
        }
        sh.in_flight.fetch_sub(1, Ordering::SeqCst);
    });
}

fn cancel(sh: &Shared, kind: Kind, query: &Query) {
    sh.cancelled.fetch_add(1, Ordering::Relaxed);
    reply_error(
        query,
        ErrorReply {
            request: kind.name().into(),
            field: "request".into(),
            message: "cancelled: the service is shutting down".into(),
            cancelled: true,
        },
    );
}

fn reply_error(query: &Query, e: ErrorReply) {
    let json = serde_json::to_vec(&e).expect("an error reply serialises");
    let _ = query
        .reply_err(json)
        .encoding(Encoding::APPLICATION_JSON)
        .wait();
}

fn answer(sh: &Shared, kind: Kind, query: &Query) {
    let empty = zenoh::bytes::ZBytes::default();
    let payload = query.payload().unwrap_or(&empty);
    let result = if payload.len() > MAX_REQUEST_BYTES {
        Err(FieldError::new(
            "request",
            format!(
                "{} bytes is more than the {MAX_REQUEST_BYTES} accepted",
                payload.len()
            ),
        ))
    } else {
        let bytes = payload.to_bytes();
        run_request(sh, kind, &bytes)
    };
    match result {
        Ok(json) => {
            sh.answered.fetch_add(1, Ordering::Relaxed);
            let key = format!("{}/{}", sh.prefix, kind.name());
            let _ = query
                .reply(key, json)
                .encoding(Encoding::APPLICATION_JSON)
                .wait();
        }
        Err(e) => {
            sh.rejected.fetch_add(1, Ordering::Relaxed);
            reply_error(
                query,
                ErrorReply {
                    request: kind.name().into(),
                    field: e.field,
                    message: e.message,
                    cancelled: false,
                },
            );
        }
    }
}

fn run_request(sh: &Shared, kind: Kind, bytes: &[u8]) -> std::result::Result<Vec<u8>, FieldError> {
    match kind {
        Kind::Reach => {
            let req: ReachRequest = parse(bytes)?;
            let out = sh.engine.reach(&req)?;
            let mut reply = out.reply;
            if req.execute == Some(true)
                && let Some(traj) = out.motion
            {
                let id = sh.motions.fetch_add(1, Ordering::SeqCst) + 1;
                reply.motion = Some(id);
                let _ = sh
                    .stream
                    .lock()
                    .expect("stream lock")
                    .send(Motion { id, traj });
            }
            Ok(json(&reply))
        }
        Kind::Imagine => {
            let req: ImagineRequest = parse(bytes)?;
            Ok(json(&sh.engine.imagine(&req)?))
        }
        Kind::Fk => {
            let req: FkRequest = parse(bytes)?;
            Ok(json(&sh.engine.fk(&req)?))
        }
        Kind::Info => {
            let text = std::str::from_utf8(bytes).unwrap_or("?").trim();
            if !(text.is_empty() || text == "{}") {
                return Err(FieldError::new("request", "info takes no request body"));
            }
            Ok(json(&sh.engine.info(&sh.prefix)))
        }
        Kind::Schema => {
            let text = std::str::from_utf8(bytes).unwrap_or("?").trim();
            if !(text.is_empty() || text == "{}") {
                return Err(FieldError::new("request", "schema takes no request body"));
            }
            Ok(json(&sh.engine.schema_reply()))
        }
    }
}

fn json<T: serde::Serialize>(v: &T) -> Vec<u8> {
    serde_json::to_vec(v).expect("a reply serialises")
}

fn now_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Publishes each motion's samples at their times; a newer motion cuts the current one short.
fn stream_motions(rx: mpsc::Receiver<Motion>, publisher: Publisher<'static>, names: Vec<String>) {
    let put = |s: &TrajectorySample| {
        let _ = publisher
            .put(serde_json::to_vec(s).expect("a sample serialises"))
            .wait();
    };
    let mut next = rx.recv().ok();
    while let Some(m) = next.take() {
        let t0 = Instant::now();
        let stamp0 = now_s();
        let n = m.traj.t_s.len();
        // The sample that ends the motion early, holding the last commanded posture.
        let cut_short = |i: usize| TrajectorySample {
            motion: m.id,
            seq: i as u64,
            stamp_s: now_s(),
            t_s: t0.elapsed().as_secs_f64(),
            name: names.clone(),
            position_rad: m.traj.q_rad[i.saturating_sub(1)].clone(),
            last: true,
            cancelled: true,
        };
        let mut i = 0;
        while i < n {
            let t = m.traj.t_s[i];
            let due = t0 + Duration::from_secs_f64(t.max(0.0));
            let wait = due.saturating_duration_since(Instant::now());
            match rx.recv_timeout(wait) {
                Ok(newer) => {
                    // Replaced: end this motion where it is, then stream the newer one.
                    put(&cut_short(i));
                    next = Some(newer);
                    break;
                }
                Err(mpsc::RecvTimeoutError::Disconnected) if i + 1 < n => {
                    // Stopping: say so with the last commanded posture.
                    put(&cut_short(i));
                    return;
                }
                Err(_) => {
                    put(&TrajectorySample {
                        motion: m.id,
                        seq: i as u64,
                        stamp_s: stamp0 + t,
                        t_s: t,
                        name: names.clone(),
                        position_rad: m.traj.q_rad[i].clone(),
                        last: i + 1 == n,
                        cancelled: false,
                    });
                    i += 1;
                }
            }
        }
        if next.is_none() {
            next = rx.recv().ok();
        }
    }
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
