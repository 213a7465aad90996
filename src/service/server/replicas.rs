//! The instances of one robot that keep versions converge on one followed schema, on Zenoh's
//! publication, querying and liveliness:
//!
//! - one instance leads: the live one with the smallest id (from the instances' liveliness
//!   tokens). It alone absorbs observations; the others leave them to it;
//! - the leader publishes each version it saves on `<prefix>/versions/<seq>` (the version
//!   file's bytes), and every instance takes a version newer than its own;
//! - each instance answers `<prefix>/instances/<id>/version_file` with its version, and asks
//!   every instance it sees appear for its own, so one that starts or comes back takes the
//!   latest at once;
//! - when the leader goes, the next smallest id leads from the latest version it took.
//!
//! Versions are ordered by their sequence number alone, whatever the instances' clocks say.

use std::collections::{BTreeSet, VecDeque};

use super::*;

/// The key chunk of published versions under the prefix.
pub const VERSIONS: &str = "versions";
/// The key chunk of each instance's version file query.
pub const VERSION_FILE: &str = "version_file";

/// The live instances, for leadership.
#[derive(Default)]
pub(super) struct Peers {
    live: Mutex<BTreeSet<String>>,
}

impl Peers {
    /// Whether `me` leads: no live instance has a smaller id.
    pub(super) fn leads(&self, me: &str) -> bool {
        self.live
            .lock()
            .expect("peers lock")
            .first()
            .is_none_or(|first| first.as_str() >= me)
    }

    /// The instance that leads, `me` among the candidates.
    pub(super) fn leader(&self, me: &str) -> String {
        let live = self.live.lock().expect("peers lock");
        live.first()
            .filter(|f| f.as_str() < me)
            .cloned()
            .unwrap_or_else(|| me.to_string())
    }
}

/// What keeps the replication running: dropped with the service.
pub(super) struct Replication {
    _tokens: Subscriber<()>,
    _versions: Subscriber<()>,
    _file: Queryable<()>,
}

/// Starts following the other instances' versions (only for a service that keeps versions).
pub(super) fn replicate(session: &zenoh::Session, sh: &Arc<Shared>) -> Result<Replication> {
    let prefix = &sh.prefix;
    let me = sh.instance.clone();
    let s = sh.clone();
    let file = session
        .declare_queryable(format!("{prefix}/{INSTANCES}/{me}/{VERSION_FILE}"))
        .callback(move |q| {
            if let Some(bytes) = s.engine.version_file() {
                let _ = q.reply(q.key_expr().clone(), bytes).wait();
            }
        })
        .wait()
        .map_err(zerr("version file queryable"))?;
    let s = sh.clone();
    let versions = session
        .declare_subscriber(format!("{prefix}/{VERSIONS}/*"))
        .callback(move |sample| {
            let from = format!("version published on {}", sample.key_expr());
            take(&s, &sample.payload().to_bytes(), &from);
        })
        .wait()
        .map_err(zerr("versions subscriber"))?;
    let (s, asker) = (sh.clone(), session.clone());
    let tokens = session
        .liveliness()
        .declare_subscriber(format!("{prefix}/{INSTANCES}/*"))
        .history(true)
        .callback(move |sample| {
            let Some(id) = sample
                .key_expr()
                .as_str()
                .rsplit('/')
                .next()
                .map(str::to_string)
            else {
                return;
            };
            let mut live = s.peers.live.lock().expect("peers lock");
            if sample.kind() == zenoh::sample::SampleKind::Put {
                live.insert(id.clone());
            } else {
                live.remove(&id);
                drop(live);
                // This one may lead now: what it holds for the last leader is absorbed.
                s.inbox.wake();
                return;
            }
            drop(live);
            if id != s.instance && sample.kind() == zenoh::sample::SampleKind::Put {
                ask_version(&s, &asker, &id);
            }
        })
        .wait()
        .map_err(zerr("instances' liveliness subscriber"))?;
    Ok(Replication {
        _tokens: tokens,
        _versions: versions,
        _file: file,
    })
}

/// Asks instance `id` for its version, off Zenoh's thread, and takes it if newer.
fn ask_version(sh: &Arc<Shared>, session: &zenoh::Session, id: &str) {
    let key = format!("{}/{INSTANCES}/{id}/{VERSION_FILE}", sh.prefix);
    let (sh, session) = (sh.clone(), session.clone());
    std::thread::spawn(move || {
        let Ok(replies) = session.get(&key).timeout(Duration::from_secs(2)).wait() else {
            return;
        };
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                take(
                    &sh,
                    &sample.payload().to_bytes(),
                    &format!("version from {key}"),
                );
            }
        }
    });
}

/// Takes a version another instance sent, if newer; a bad one is reported on `schema`.
fn take(sh: &Shared, bytes: &[u8], from: &str) {
    if let Err(e) = sh.engine.adopt(bytes, from) {
        sh.engine.note_error(&e.to_string());
    }
}

/// After a batch: the leader publishes the version it saved, if it is new.
pub(super) fn publish(sh: &Shared, session: &zenoh::Session, published: &mut u64) {
    let Some(v) = sh.engine.version() else {
        return;
    };
    if v.seq <= *published {
        return;
    }
    if let Some(bytes) = sh.engine.version_file() {
        let _ = session
            .put(format!("{}/{VERSIONS}/{}", sh.prefix, v.seq), bytes)
            .wait();
    }
    *published = v.seq;
}

/// The observations a follower left to the leader since the last version it took: if the
/// leader dies before its next version comes, the one that leads next absorbs them (those the
/// versions it took name by id are passed over as taken).
#[derive(Default)]
pub(super) struct Held {
    observations: VecDeque<Vec<u8>>,
    seq: u64,
}

/// The most observations a follower holds for the leader (the oldest go first).
const HELD: usize = 4096;

impl Held {
    /// Holds `batch`, left to the leader while the version taken is `seq`.
    pub(super) fn hold(&mut self, batch: Vec<Vec<u8>>, seq: u64) {
        if seq != self.seq {
            // A newer version from the leader: it holds what was left to it before.
            self.observations.clear();
            self.seq = seq;
        }
        self.observations.extend(batch);
        while self.observations.len() > HELD {
            self.observations.pop_front();
        }
    }

    /// What is held, then `batch`.
    pub(super) fn take_before(&mut self, batch: Vec<Vec<u8>>) -> Vec<Vec<u8>> {
        if self.observations.is_empty() {
            return batch;
        }
        let mut all: Vec<Vec<u8>> = self.observations.drain(..).collect();
        all.extend(batch);
        all
    }
}
