//! What the server shares between its threads: each page's queue, the open requests and
//! heads, the counts, and the slots that give their places back when dropped.

#[allow(unused_imports)]
use super::*;

/// One page's messages, waiting for its socket.
#[derive(Default)]
pub(super) struct Queue {
    pub(super) msgs: VecDeque<Arc<str>>,
    pub(super) bytes: usize,
    pub(super) closed: bool,
}

pub(super) struct Page {
    pub(super) queue: Mutex<Queue>,
    pub(super) ready: Condvar,
}

impl Page {
    /// Queues `msg`, dropping the oldest while over `max` messages or `max_bytes`; how many
    /// were dropped.
    pub(super) fn push(&self, msg: &Arc<str>, max: usize, max_bytes: usize) -> u64 {
        let mut q = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        q.bytes += msg.len();
        q.msgs.push_back(msg.clone());
        let dropped = Page::trim(&mut q, max, max_bytes);
        drop(q);
        self.ready.notify_one();
        dropped
    }

    /// Puts back `older` (taken but not written) before what is queued, then trims.
    pub(super) fn put_back(&self, older: Vec<Arc<str>>, max: usize, max_bytes: usize) -> u64 {
        let mut q = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        for m in older.into_iter().rev() {
            q.bytes += m.len();
            q.msgs.push_front(m);
        }
        Page::trim(&mut q, max, max_bytes)
    }

    pub(super) fn trim(q: &mut Queue, max: usize, max_bytes: usize) -> u64 {
        let mut dropped = 0;
        while q.msgs.len() > max || (q.bytes > max_bytes && q.msgs.len() > 1) {
            if let Some(old) = q.msgs.pop_front() {
                q.bytes -= old.len();
                dropped += 1;
            }
        }
        dropped
    }

    /// Everything queued, once some is or after `wait`; `None` once the server stops.
    pub(super) fn take(&self, wait: Duration) -> Option<Vec<Arc<str>>> {
        let mut q = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        if q.msgs.is_empty() && !q.closed {
            q = self
                .ready
                .wait_timeout(q, wait)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
        if q.closed {
            return None;
        }
        q.bytes = 0;
        Some(q.msgs.drain(..).collect())
    }

    pub(super) fn close(&self) {
        self.queue.lock().unwrap_or_else(|p| p.into_inner()).closed = true;
        self.ready.notify_all();
    }
}

pub(super) struct Shared {
    pub(super) cfg: WebConfig,
    pub(super) gate: Gate,
    pub(super) page: Arc<str>,
    pub(super) stop: AtomicBool,
    pub(super) pages: Mutex<Vec<Arc<Page>>>,
    pub(super) requests: AtomicUsize,
    /// Connections still sending their head: an id, a handle to close it by, the peer, since when.
    pub(super) heads: Mutex<Vec<(u64, TcpStream, SocketAddr, Instant)>>,
    pub(super) next_head: AtomicU64,
    pub(super) connections: AtomicU64,
    pub(super) busy: AtomicU64,
    pub(super) evicted: AtomicU64,
    pub(super) forbidden: AtomicU64,
    pub(super) timed_out: AtomicU64,
    pub(super) dropped: AtomicU64,
    pub(super) throttle: Throttle,
}

impl Shared {
    /// A log line for `cause`, throttled.
    pub(super) fn log(&self, cause: &str, line: impl FnOnce() -> String) {
        if let Some(sink) = &self.cfg.log
            && let Some(l) = self.throttle.admit(cause, Instant::now(), &line())
        {
            sink(&l);
        }
    }

    pub(super) fn pages(&self) -> std::sync::MutexGuard<'_, Vec<Arc<Page>>> {
        self.pages.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub(super) fn heads(
        &self,
    ) -> std::sync::MutexGuard<'_, Vec<(u64, TcpStream, SocketAddr, Instant)>> {
        self.heads.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Closes the connection that has been sending its head longest (past [`EVICT_AFTER`]);
    /// whether there was one. Its thread sees the end of its stream and gives its slot back.
    pub(super) fn evict_slowest_head(&self) -> bool {
        let mut heads = self.heads();
        let oldest = heads
            .iter()
            .enumerate()
            .filter(|(_, h)| h.3.elapsed() > EVICT_AFTER)
            .min_by_key(|(_, h)| h.3)
            .map(|(i, _)| i);
        let Some(i) = oldest else {
            return false;
        };
        let (_, stream, peer, since) = heads.swap_remove(i);
        drop(heads);
        let _ = stream.shutdown(Shutdown::Both);
        self.evicted.fetch_add(1, Ordering::Relaxed);
        self.log("evicted", || {
            format!(
                "web: closed {peer}: its head was still incomplete after {:.1} s with {} requests \
                 open",
                since.elapsed().as_secs_f64(),
                self.cfg.max_requests
            )
        });
        true
    }
}

/// A connection among those sending their head, until dropped.
pub(super) struct HeadEntry<'a>(pub(super) &'a Shared, pub(super) Option<u64>);

impl Drop for HeadEntry<'_> {
    fn drop(&mut self) {
        if let Some(id) = self.1 {
            self.0.heads().retain(|h| h.0 != id);
        }
    }
}

/// A connection's place among `max_requests`, given back when dropped.
pub(super) struct RequestSlot(pub(super) Arc<Shared>);

impl Drop for RequestSlot {
    fn drop(&mut self) {
        self.0.requests.fetch_sub(1, Ordering::SeqCst);
    }
}

/// A page's place among `max_pages`: dropped (the page closed, failed or was closed), it leaves
/// the list at once.
pub(super) struct PageSlot {
    pub(super) shared: Arc<Shared>,
    pub(super) page: Arc<Page>,
}

impl Drop for PageSlot {
    fn drop(&mut self) {
        self.shared.pages().retain(|p| !Arc::ptr_eq(p, &self.page));
    }
}
