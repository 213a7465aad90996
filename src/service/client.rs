//! A client of one robot's fleet of services: it knows which instances are alive from their
//! liveliness tokens (`<prefix>/instances/<id>`), spreads its queries over them in turn on each
//! instance's own keys, and retries a query that an instance did not answer on another live
//! one within the call's deadline.
//!
//! A query that changes the world (a reach with `execute`) is retried only where the instance
//! said it did not run it (busy, shutting down): one that went unanswered may have run, and the
//! client says so instead of running it twice. Observations carry an id, and each instance
//! takes an id once however often it is published.
//!
//! ```no_run
//! # fn main() -> bodyschema::Result<()> {
//! use bodyschema::service::client::{Client, ClientConfig};
//! use bodyschema::service::server::zenoh_config;
//! let zenoh = zenoh_config(None, &[], &["tcp/127.0.0.1:7447".into()], false)?;
//! let client = Client::connect(ClientConfig::new(zenoh, "bodyschema/icub"))?;
//! client.wait_for(1, std::time::Duration::from_secs(5))?;
//! // The positions at the current posture, from whichever instance's turn it is.
//! let answer = client.ask("fk", b"{}", true)?;
//! println!("{} answered", answer.instance);
//! # Ok(()) }
//! ```

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::query::ConsolidationMode;
use zenoh::sample::SampleKind;

use super::protocol::{ErrorReply, Observation};
use super::server::INSTANCES;
use crate::{Error, Result};

/// How a client reaches its fleet.
#[derive(Debug, Clone)]
pub struct ClientConfig {
    /// The Zenoh session's configuration ([`super::server::zenoh_config`] builds one).
    pub zenoh: zenoh::Config,
    /// The services' key prefix (`bodyschema/<robot>` unless they were given another).
    pub prefix: String,
    /// Each call's deadline, its retries included.
    pub deadline: Duration,
    /// How long one attempt waits for its instance before the query goes to another.
    pub attempt: Duration,
}

impl ClientConfig {
    /// A client of the services under `prefix`: a 2 s deadline, 250 ms per attempt.
    pub fn new(zenoh: zenoh::Config, prefix: impl Into<String>) -> ClientConfig {
        ClientConfig {
            zenoh,
            prefix: prefix.into(),
            deadline: Duration::from_secs(2),
            attempt: Duration::from_millis(250),
        }
    }
}

/// A query's answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    /// The instance that answered.
    pub instance: String,
    /// The reply's payload (JSON), or the instance's error reply.
    pub reply: std::result::Result<Vec<u8>, ErrorReply>,
    /// Instances asked, the one that answered included.
    pub attempts: usize,
}

/// A client of one robot's fleet of services.
pub struct Client {
    session: zenoh::Session,
    prefix: String,
    live: Arc<Mutex<BTreeSet<String>>>,
    _watch: zenoh::pubsub::Subscriber<()>,
    turn: AtomicUsize,
    observations: AtomicU64,
    deadline: Duration,
    attempt: Duration,
}

impl Client {
    /// Opens a session and starts watching the fleet's liveliness tokens.
    pub fn connect(config: ClientConfig) -> Result<Client> {
        super::server::check_prefix(&config.prefix)?;
        for (name, d) in [("deadline", config.deadline), ("attempt", config.attempt)] {
            if d.is_zero() || d > Duration::from_secs(3600) {
                return Err(Error::Invalid(format!(
                    "client {name} {d:?} is not in (0, 3600] s"
                )));
            }
        }
        let zerr = |what: &'static str| {
            move |e: zenoh::Error| Error::Invalid(format!("zenoh {what}: {e}"))
        };
        let session = zenoh::open(config.zenoh).wait().map_err(zerr("session"))?;
        let live = Arc::new(Mutex::new(BTreeSet::new()));
        let tokens = format!("{}/{INSTANCES}/*", config.prefix);
        let seen = live.clone();
        let watch = session
            .liveliness()
            .declare_subscriber(&tokens)
            .history(true)
            .callback(move |sample| {
                let Some(id) = sample.key_expr().as_str().rsplit('/').next() else {
                    return;
                };
                let mut live = seen.lock().expect("live lock");
                match sample.kind() {
                    SampleKind::Put => live.insert(id.to_string()),
                    SampleKind::Delete => live.remove(id),
                };
            })
            .wait()
            .map_err(zerr("liveliness subscriber"))?;
        Ok(Client {
            session,
            prefix: config.prefix,
            live,
            _watch: watch,
            turn: AtomicUsize::new(0),
            observations: AtomicU64::new(0),
            deadline: config.deadline,
            attempt: config.attempt,
        })
    }

    /// The instances alive now, by id.
    pub fn instances(&self) -> Vec<String> {
        self.live
            .lock()
            .expect("live lock")
            .iter()
            .cloned()
            .collect()
    }

    /// Waits until at least `n` instances are alive.
    pub fn wait_for(&self, n: usize, timeout: Duration) -> Result<()> {
        let until = Instant::now() + timeout;
        loop {
            let alive = self.live.lock().expect("live lock").len();
            if alive >= n {
                return Ok(());
            }
            if Instant::now() >= until {
                return Err(Error::Invalid(format!(
                    "{alive} of {n} instances of {} alive after {timeout:?}",
                    self.prefix
                )));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Asks the next live instance in turn the query `kind` (`reach`, `imagine`, `fk`, `info`,
    /// `schema`) with `payload`, and another one where it gives no answer within the attempt's
    /// time, until the deadline. Where `idempotent` is false, an unanswered query is not sent
    /// again (it may have run): that is an error naming the instance.
    pub fn ask(&self, kind: &str, payload: &[u8], idempotent: bool) -> Result<Answer> {
        let until = Instant::now() + self.deadline;
        let mut failed: BTreeSet<String> = BTreeSet::new();
        let mut attempts = 0;
        loop {
            let now = Instant::now();
            if now >= until {
                return Err(Error::Invalid(format!(
                    "{kind}: no instance of {} answered within {:?} ({attempts} asked{})",
                    self.prefix,
                    self.deadline,
                    if failed.is_empty() {
                        String::new()
                    } else {
                        format!(
                            ": {}",
                            failed.iter().cloned().collect::<Vec<_>>().join(", ")
                        )
                    }
                )));
            }
            let Some(instance) = self.pick(&mut failed) else {
                std::thread::sleep(Duration::from_millis(2));
                continue;
            };
            attempts += 1;
            let wait = self.attempt.min(until - now);
            let replies = self
                .session
                .get(format!("{}/{INSTANCES}/{instance}/{kind}", self.prefix))
                .payload(payload.to_vec())
                .encoding(Encoding::APPLICATION_JSON)
                // The first reply is the answer: waiting for the query's end costs a round trip.
                .consolidation(ConsolidationMode::None)
                .timeout(wait)
                .wait()
                .map_err(|e| Error::Invalid(format!("zenoh query {kind}: {e}")))?;
            let reply = match replies.recv_deadline(now + wait) {
                Ok(Some(reply)) => reply.into_result(),
                // No reply in time, or the instance went away with the query.
                Ok(None) | Err(_) => {
                    if !idempotent {
                        return Err(Error::Invalid(format!(
                            "{kind}: instance {instance} of {} gave no answer within {wait:?}; \
                             not sent again, since it may have run",
                            self.prefix
                        )));
                    }
                    failed.insert(instance);
                    continue;
                }
            };
            let reply = match reply {
                Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
                Err(e) => {
                    let bytes = e.payload().to_bytes();
                    match serde_json::from_slice::<ErrorReply>(&bytes) {
                        // Not run there: another instance may take it.
                        Ok(r) if r.busy || r.cancelled => {
                            failed.insert(instance);
                            continue;
                        }
                        Ok(r) => Err(r),
                        Err(_) => Err(ErrorReply {
                            request: kind.into(),
                            field: "request".into(),
                            message: crate::logs::clip_to(&String::from_utf8_lossy(&bytes), 1024)
                                .into_owned(),
                            cancelled: false,
                            busy: false,
                        }),
                    }
                }
            };
            return Ok(Answer {
                instance,
                reply,
                attempts,
            });
        }
    }

    /// Publishes one observation to every instance, with an id of this client's where it has
    /// none; returns the id. Each instance takes an id once.
    pub fn observe(&self, observation: &Observation) -> Result<String> {
        let mut obs = observation.clone();
        let id = obs.id.get_or_insert_with(|| {
            let n = self.observations.fetch_add(1, Ordering::Relaxed);
            format!("{}-{n}", self.session.zid())
        });
        let id = id.clone();
        let json = serde_json::to_vec(&obs).expect("an observation serialises");
        self.session
            .put(format!("{}/observations", self.prefix), json)
            .encoding(Encoding::APPLICATION_JSON)
            .wait()
            .map_err(|e| Error::Invalid(format!("zenoh observations: {e}")))?;
        Ok(id)
    }

    /// The next live instance in turn that has not failed this call; once every live one has,
    /// they are all tried again.
    fn pick(&self, failed: &mut BTreeSet<String>) -> Option<String> {
        let live = self.live.lock().expect("live lock");
        if live.is_empty() {
            return None;
        }
        if live.iter().all(|i| failed.contains(i)) {
            failed.clear();
        }
        let open: Vec<&String> = live.iter().filter(|i| !failed.contains(*i)).collect();
        let k = self.turn.fetch_add(1, Ordering::Relaxed) % open.len();
        Some(open[k].clone())
    }
}
