//! What the service sends and takes besides answers: the trajectory stream of executed
//! motions, the watchers' taps (the live page's bridge) and the inbox of observations.

#[allow(unused_imports)]
use super::*;

/// An executed motion for the streamer.
pub(super) struct Motion {
    pub(super) id: u64,
    pub(super) traj: TrajectoryReply,
}

/// Messages a watcher may be behind by; past it, it misses the newest (the web server's own
/// queues then drop their oldest, so it is rarely reached).
pub(super) const TAP_QUEUE: usize = 1024;

/// A joint state larger than this is forwarded to watchers re-encoded from what was read, so
/// that padding (spaces, long digit strings) cannot make each forwarded message up to a
/// request's size.
pub(super) const COMPACT_ABOVE: usize = 4096;

/// The watchers' channels; a watcher that has gone is dropped at the next message.
#[derive(Default)]
pub(super) struct Taps(pub(super) Mutex<Vec<mpsc::SyncSender<Tap>>>);

impl Taps {
    /// An accepted joint state, as sent (`payload`) or, when large, re-encoded from `read`.
    pub(super) fn send_joint_states(&self, payload: &[u8], read: &JointStates) {
        if payload.len() <= COMPACT_ABOVE {
            return self.send("joint_states", payload);
        }
        if self.0.lock().expect("taps lock").is_empty() {
            return;
        }
        let compact = match &read.name {
            Some(name) => serde_json::json!({ "name": name, "position_rad": read.position_rad }),
            None => serde_json::json!({ "position_rad": read.position_rad }),
        };
        self.send(
            "joint_states",
            &serde_json::to_vec(&compact).expect("JSON serialises"),
        );
    }

    pub(super) fn send(&self, topic: &'static str, payload: &[u8]) {
        let mut taps = self.0.lock().expect("taps lock");
        if taps.is_empty() {
            return;
        }
        let payload: Arc<[u8]> = Arc::from(payload);
        taps.retain(|t| {
            !matches!(
                t.try_send(Tap {
                    topic,
                    payload: payload.clone(),
                }),
                Err(mpsc::TrySendError::Disconnected(_))
            )
        });
    }
}

/// Observations waiting to be followed; past this many, or [`INBOX_BYTES`], the oldest are
/// dropped and counted.
pub(super) const INBOX: usize = 256;
pub(super) const INBOX_BYTES: usize = 4 << 20;

/// Observations on their way from the subscriber to the thread that follows them. Following one
/// can rebuild the networks (milliseconds): on Zenoh's receiving thread that would hold up every
/// query behind a flood of them.
#[derive(Default)]
pub(super) struct Inbox {
    pub(super) queue: Mutex<(VecDeque<Vec<u8>>, usize, bool)>,
    pub(super) ready: Condvar,
    pub(super) dropped: AtomicU64,
    /// Set under the queue's lock: `take` returns (maybe empty) once.
    pub(super) woken: AtomicBool,
}

impl Inbox {
    pub(super) fn push(&self, payload: Vec<u8>) {
        let mut q = self.queue.lock().expect("inbox lock");
        q.1 += payload.len();
        q.0.push_back(payload);
        while q.0.len() > INBOX || q.1 > INBOX_BYTES {
            let Some(old) = q.0.pop_front() else { break };
            q.1 -= old.len();
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        drop(q);
        self.ready.notify_one();
    }

    /// Everything waiting, once there is some (or once woken); `None` once closed.
    pub(super) fn take(&self) -> Option<Vec<Vec<u8>>> {
        let mut q = self.queue.lock().expect("inbox lock");
        while q.0.is_empty() && !q.2 && !self.woken.swap(false, Ordering::SeqCst) {
            q = self.ready.wait(q).expect("inbox lock");
        }
        if q.2 {
            return None;
        }
        q.1 = 0;
        Some(q.0.drain(..).collect())
    }

    /// Lets the follower run once with nothing new (the fleet's leader changed).
    pub(super) fn wake(&self) {
        let _q = self.queue.lock().expect("inbox lock");
        self.woken.store(true, Ordering::SeqCst);
        self.ready.notify_one();
    }

    pub(super) fn close(&self) {
        self.queue.lock().expect("inbox lock").2 = true;
        self.ready.notify_all();
    }
}

pub(super) fn now_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Publishes each motion's samples at their times; a newer motion cuts the current one short.
pub(super) fn stream_motions(
    rx: mpsc::Receiver<Motion>,
    publisher: Publisher<'static>,
    names: Vec<String>,
    taps: &Taps,
) {
    let put = |s: &TrajectorySample| {
        let bytes = serde_json::to_vec(s).expect("a sample serialises");
        taps.send("trajectory", &bytes);
        let _ = publisher.put(bytes).wait();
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
