//! The live page (`serve --web`): plain HTTP serves the 3D view of the service's robot at `/`,
//! and a WebSocket at `/ws` carries every trajectory sample the service publishes and every
//! joint state it accepts, so that the robot on the page moves as it is commanded.
//!
//! Each WebSocket message is `{"topic": "trajectory" | "joint_states", "data": <the message as
//! on the Zenoh key>}`. The server only sends; what a page sends is read and ignored.
//!
//! The server is written for peers that misbehave (see [`WebConfig`] for the bounds):
//! - a request's head must arrive within a timeout, and a client that closes is let go;
//! - at most so many requests are read at once and so many pages follow; past the first cap
//!   the connection that has been sending its head longest is closed to make room (slowloris
//!   clients push each other out, not a page's own request), and past both caps 503;
//! - a request whose `Host` is not this server, or whose `Origin` is another site, gets 403, so
//!   that no other web page the operator visits can read the stream (DNS rebinding, cross-site
//!   WebSocket hijacking);
//! - each page has a bounded queue that drops its oldest messages, counted, when the page reads
//!   too slowly; a page whose socket takes nothing for a while, or that is silent past the idle
//!   timeout (it is pinged), is closed and its slot freed at once;
//! - every response is written whole and the socket is shut down for writing and drained
//!   before it is closed, so that unread bytes from the client (a pipelined request, a body)
//!   never reset the connection under the page.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::net::{IpAddr, Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use super::server::{Tap, lower_priority};
use crate::logs::{Throttle, clip};
use crate::{Error, Result};

/// Most pages following at once by default; a further one is refused with 503.
pub const MAX_CLIENTS: usize = 32;
/// Most bytes of a request's head.
const MAX_HEAD: usize = 16 << 10;
/// A response must be written whole within this, however steadily the client reads.
const SEND_WITHIN: Duration = Duration::from_secs(60);
/// After a response, what the client still sends is read and dropped for at most this long (and
/// [`LINGER_BYTES`]) before the socket is closed.
const LINGER: Duration = Duration::from_secs(2);
const LINGER_BYTES: usize = 1 << 20;
/// How often a waiting connection looks at the stop flag.
const TICK: Duration = Duration::from_millis(50);
/// A head still incomplete after this may be closed to make room at the cap.
const EVICT_AFTER: Duration = Duration::from_millis(250);

/// A sink for the server's log lines (refused connections, closed pages), already throttled.
pub type LogSink = Arc<dyn Fn(&str) + Send + Sync>;

/// The web server's bounds and who may use it. [`WebConfig::default`] has the values below.
#[derive(Clone)]
pub struct WebConfig {
    /// Origins a page may be loaded from beside the server's own (`http://host:port`,
    /// `https://host`, or `null`). A request with any other `Origin` gets 403; one without
    /// (not from a browser) is let through.
    pub allow_origins: Vec<String>,
    /// Names the server may be reached by beside its address (`robot.lab`, any port; or
    /// `robot.lab:8080`). The address it listens on, and `localhost`'s names when that is a
    /// loopback address, always are. A request with any other `Host` gets 403.
    pub allow_hosts: Vec<String>,
    /// The whole request head must arrive within this (10 s); a slower one gets 408.
    pub header_timeout: Duration,
    /// A write that makes no progress for this long closes the connection (10 s); a page whose
    /// socket has not taken everything queued for it within this is closed.
    pub write_timeout: Duration,
    /// A page that sends nothing for this long, pongs included, is closed (30 s); it is pinged
    /// every third of it.
    pub idle_timeout: Duration,
    /// Connections whose request is read or answered at once (32); more get 503.
    pub max_requests: usize,
    /// Pages following at once ([`MAX_CLIENTS`]); more get 503.
    pub max_pages: usize,
    /// Messages queued for one page (256); past it, or past `queue_bytes`, the oldest are
    /// dropped and counted.
    pub queue: usize,
    /// Bytes queued for one page (1 MiB).
    pub queue_bytes: usize,
    /// Where the server's log lines go (throttled, peer text clipped); none by default.
    pub log: Option<LogSink>,
}

impl Default for WebConfig {
    fn default() -> WebConfig {
        WebConfig {
            allow_origins: Vec::new(),
            allow_hosts: Vec::new(),
            header_timeout: Duration::from_secs(10),
            write_timeout: Duration::from_secs(10),
            idle_timeout: Duration::from_secs(30),
            max_requests: 32,
            max_pages: MAX_CLIENTS,
            queue: 256,
            queue_bytes: 1 << 20,
            log: None,
        }
    }
}

impl std::fmt::Debug for WebConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WebConfig")
            .field("allow_origins", &self.allow_origins)
            .field("allow_hosts", &self.allow_hosts)
            .field("header_timeout", &self.header_timeout)
            .field("write_timeout", &self.write_timeout)
            .field("idle_timeout", &self.idle_timeout)
            .field("max_requests", &self.max_requests)
            .field("max_pages", &self.max_pages)
            .field("queue", &self.queue)
            .field("queue_bytes", &self.queue_bytes)
            .field("log", &self.log.is_some())
            .finish()
    }
}

/// What the server has done so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WebStats {
    /// Connections accepted so far, refused ones included.
    pub connections: u64,
    /// Pages following now.
    pub pages: usize,
    /// Connections whose request is being read or answered now.
    pub requests: usize,
    /// Connections refused with 503: too many requests or pages at once.
    pub busy: u64,
    /// Connections closed while sending their head, to make room for a newer one at the cap.
    pub evicted: u64,
    /// Requests refused with 403: a `Host` or `Origin` not allowed.
    pub forbidden: u64,
    /// Connections closed for a timeout: a head too slow, a page silent or not reading.
    pub timed_out: u64,
    /// Messages dropped, oldest first, from the queues of pages that read too slowly.
    pub dropped: u64,
}

/// The page for `service`: its robot (`model`, the service's own description, drawn by its URDF
/// `visuals` when given), following the stream from the service's current posture.
pub fn live_page(
    model: &crate::kinematics::Model,
    visuals: Option<&crate::kinematics::visual::Visuals>,
    service: &super::server::Service,
) -> Result<String> {
    let e = service.engine();
    let mut v = crate::view::View::new(&format!("{} live: {}", e.robot(), service.prefix()));
    v.note(format!(
        "following {p}/trajectory and {p}/joint_states",
        p = service.prefix()
    ));
    let robot = v.add_robot(model, nalgebra::Isometry3::identity(), &[])?;
    if let Some(visuals) = visuals {
        v.add_robot_visuals(robot, visuals)?;
    }
    v.follow(robot, "/ws", e.joints(), &e.current())?;
    v.to_html()
}

/// The address `--web ADDR` listens on: `ADDR` itself, or `127.0.0.1:PORT` for a bare port.
pub fn listen_addr(addr: &str) -> String {
    match addr.trim().parse::<u16>() {
        Ok(port) => format!("127.0.0.1:{port}"),
        Err(_) => addr.trim().to_string(),
    }
}

/// An origin as compared: scheme, host and port (the scheme's default when not given), or
/// `null`.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Origin {
    Null,
    Site {
        scheme: String,
        host: String,
        port: u16,
    },
}

impl Origin {
    fn parse(text: &str) -> Option<Origin> {
        let t = text.trim().to_ascii_lowercase();
        if t == "null" {
            return Some(Origin::Null);
        }
        let (scheme, rest) = t.split_once("://")?;
        let default = match scheme {
            "http" => 80,
            "https" => 443,
            _ => return None,
        };
        let rest = rest.strip_suffix('/').unwrap_or(rest);
        let (host, port) = split_host(rest)?;
        Some(Origin::Site {
            scheme: scheme.to_string(),
            host,
            port: port.unwrap_or(default),
        })
    }
}

/// `host[:port]` (an IPv6 address in brackets) as a lower-case host and its port; `None` when
/// it is not that.
fn split_host(text: &str) -> Option<(String, Option<u16>)> {
    let t = text.to_ascii_lowercase();
    let (host, port) = if let Some(v6) = t.strip_prefix('[') {
        let (addr, after) = v6.split_once(']')?;
        addr.parse::<std::net::Ipv6Addr>().ok()?;
        let port = match after {
            "" => None,
            p => Some(p.strip_prefix(':')?),
        };
        (format!("[{addr}]"), port)
    } else {
        match t.rsplit_once(':') {
            Some((h, p)) => (h.to_string(), Some(p)),
            None => (t.clone(), None),
        }
    };
    let ok = |c: char| c.is_ascii_alphanumeric() || "-._".contains(c);
    if host.is_empty() || !(host.starts_with('[') || host.chars().all(ok)) {
        return None;
    }
    let port = match port {
        Some(p) => Some(p.parse::<u16>().ok()?),
        None => None,
    };
    Some((host, port))
}

/// Who may use the server: checked before anything is served.
struct Gate {
    origins: Vec<Origin>,
    /// Allowed names, with the port when one was given.
    hosts: Vec<(String, Option<u16>)>,
}

impl Gate {
    fn new(cfg: &WebConfig) -> Result<Gate> {
        let origins = cfg
            .allow_origins
            .iter()
            .map(|o| {
                Origin::parse(o).ok_or_else(|| {
                    Error::Invalid(format!(
                        "--web-allow-origin '{}': give scheme://host[:port] (http or https, no \
                         path) or null",
                        clip(o)
                    ))
                })
            })
            .collect::<Result<_>>()?;
        let hosts = cfg
            .allow_hosts
            .iter()
            .map(|h| {
                split_host(h.trim()).ok_or_else(|| {
                    Error::Invalid(format!(
                        "--web-allow-host '{}': give a host name or address, with :port or not",
                        clip(h)
                    ))
                })
            })
            .collect::<Result<_>>()?;
        Ok(Gate { origins, hosts })
    }

    /// Whether `host` (the request's `Host`) names this server, reached at `local`.
    fn host_ok(&self, host: &str, local: SocketAddr) -> bool {
        let Some((name, port)) = split_host(host.trim()) else {
            return false;
        };
        if self
            .hosts
            .iter()
            .any(|(n, p)| *n == name && (p.is_none() || *p == port))
        {
            return true;
        }
        if port.unwrap_or(80) != local.port() {
            return false;
        }
        let ip = name
            .trim_start_matches('[')
            .trim_end_matches(']')
            .parse::<IpAddr>();
        match ip {
            Ok(ip) => {
                let localhost = [
                    IpAddr::from([127, 0, 0, 1]),
                    IpAddr::from([0u16, 0, 0, 0, 0, 0, 0, 1]),
                ];
                ip == local.ip() || (local.ip().is_loopback() && localhost.contains(&ip))
            }
            Err(_) => local.ip().is_loopback() && name == "localhost",
        }
    }

    /// Whether a request with this `Origin` and (already checked) `Host` may be answered.
    fn origin_ok(&self, origin: &str, host: &str) -> bool {
        let Some(o) = Origin::parse(origin) else {
            return false;
        };
        if self.origins.contains(&o) {
            return true;
        }
        match (&o, split_host(host.trim())) {
            (Origin::Site { scheme, host, port }, Some((h, p))) => {
                scheme == "http" && *host == h && *port == p.unwrap_or(80)
            }
            _ => false,
        }
    }
}

/// One page's messages, waiting for its socket.
#[derive(Default)]
struct Queue {
    msgs: VecDeque<Arc<str>>,
    bytes: usize,
    closed: bool,
}

struct Page {
    queue: Mutex<Queue>,
    ready: Condvar,
}

impl Page {
    /// Queues `msg`, dropping the oldest while over `max` messages or `max_bytes`; how many
    /// were dropped.
    fn push(&self, msg: &Arc<str>, max: usize, max_bytes: usize) -> u64 {
        let mut q = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        q.bytes += msg.len();
        q.msgs.push_back(msg.clone());
        let dropped = Page::trim(&mut q, max, max_bytes);
        drop(q);
        self.ready.notify_one();
        dropped
    }

    /// Puts back `older` (taken but not written) before what is queued, then trims.
    fn put_back(&self, older: Vec<Arc<str>>, max: usize, max_bytes: usize) -> u64 {
        let mut q = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        for m in older.into_iter().rev() {
            q.bytes += m.len();
            q.msgs.push_front(m);
        }
        Page::trim(&mut q, max, max_bytes)
    }

    fn trim(q: &mut Queue, max: usize, max_bytes: usize) -> u64 {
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
    fn take(&self, wait: Duration) -> Option<Vec<Arc<str>>> {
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

    fn close(&self) {
        self.queue.lock().unwrap_or_else(|p| p.into_inner()).closed = true;
        self.ready.notify_all();
    }
}

struct Shared {
    cfg: WebConfig,
    gate: Gate,
    page: Arc<str>,
    stop: AtomicBool,
    pages: Mutex<Vec<Arc<Page>>>,
    requests: AtomicUsize,
    /// Connections still sending their head: an id, a handle to close it by, the peer, since when.
    heads: Mutex<Vec<(u64, TcpStream, SocketAddr, Instant)>>,
    next_head: AtomicU64,
    connections: AtomicU64,
    busy: AtomicU64,
    evicted: AtomicU64,
    forbidden: AtomicU64,
    timed_out: AtomicU64,
    dropped: AtomicU64,
    throttle: Throttle,
}

impl Shared {
    /// A log line for `cause`, throttled.
    fn log(&self, cause: &str, line: impl FnOnce() -> String) {
        if let Some(sink) = &self.cfg.log
            && let Some(l) = self.throttle.admit(cause, Instant::now(), &line())
        {
            sink(&l);
        }
    }

    fn pages(&self) -> std::sync::MutexGuard<'_, Vec<Arc<Page>>> {
        self.pages.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn heads(&self) -> std::sync::MutexGuard<'_, Vec<(u64, TcpStream, SocketAddr, Instant)>> {
        self.heads.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Closes the connection that has been sending its head longest (past [`EVICT_AFTER`]);
    /// whether there was one. Its thread sees the end of its stream and gives its slot back.
    fn evict_slowest_head(&self) -> bool {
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
struct HeadEntry<'a>(&'a Shared, Option<u64>);

impl Drop for HeadEntry<'_> {
    fn drop(&mut self) {
        if let Some(id) = self.1 {
            self.0.heads().retain(|h| h.0 != id);
        }
    }
}

/// A connection's place among `max_requests`, given back when dropped.
struct RequestSlot(Arc<Shared>);

impl Drop for RequestSlot {
    fn drop(&mut self) {
        self.0.requests.fetch_sub(1, Ordering::SeqCst);
    }
}

/// A page's place among `max_pages`: dropped (the page closed, failed or was closed), it leaves
/// the list at once.
struct PageSlot {
    shared: Arc<Shared>,
    page: Arc<Page>,
}

impl Drop for PageSlot {
    fn drop(&mut self) {
        self.shared.pages().retain(|p| !Arc::ptr_eq(p, &self.page));
    }
}

/// The running web server. Dropped, it stops accepting and closes every page's socket.
pub struct WebServer {
    addr: SocketAddr,
    shared: Arc<Shared>,
    acceptor: Option<std::thread::JoinHandle<()>>,
}

impl WebServer {
    /// Serves `page` at `addr` (port 0: any free port; a bare port: on 127.0.0.1) and forwards
    /// `taps` to every page connected to `/ws`, with the default [`WebConfig`].
    pub fn start(addr: &str, page: String, taps: mpsc::Receiver<Tap>) -> Result<WebServer> {
        WebServer::start_with(addr, page, taps, WebConfig::default())
    }

    /// [`WebServer::start`] with the bounds and allowances of `cfg`.
    pub fn start_with(
        addr: &str,
        page: String,
        taps: mpsc::Receiver<Tap>,
        cfg: WebConfig,
    ) -> Result<WebServer> {
        let gate = Gate::new(&cfg)?;
        for (what, d) in [
            ("header timeout", cfg.header_timeout),
            ("write timeout", cfg.write_timeout),
            ("idle timeout", cfg.idle_timeout),
        ] {
            if d.is_zero() {
                return Err(Error::Invalid(format!("web server: the {what} is zero")));
            }
        }
        if cfg.max_requests == 0 || cfg.max_pages == 0 || cfg.queue == 0 {
            return Err(Error::Invalid(format!(
                "web server: max_requests {}, max_pages {} and queue {} must be at least 1",
                cfg.max_requests, cfg.max_pages, cfg.queue
            )));
        }
        let addr = listen_addr(addr);
        let listener = TcpListener::bind(&addr)
            .map_err(|e| Error::Invalid(format!("--web {addr}: cannot listen: {e}")))?;
        let local = listener
            .local_addr()
            .map_err(|e| Error::Invalid(format!("--web {addr}: {e}")))?;
        listener
            .set_nonblocking(true)
            .map_err(|e| Error::Invalid(format!("--web {addr}: {e}")))?;
        let shared = Arc::new(Shared {
            cfg,
            gate,
            page: Arc::from(page),
            stop: AtomicBool::new(false),
            pages: Mutex::default(),
            requests: AtomicUsize::new(0),
            heads: Mutex::default(),
            next_head: AtomicU64::new(0),
            connections: AtomicU64::new(0),
            busy: AtomicU64::new(0),
            evicted: AtomicU64::new(0),
            forbidden: AtomicU64::new(0),
            timed_out: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            throttle: Throttle::default(),
        });
        {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("bodyschema-web-fanout".into())
                .spawn(move || {
                    lower_priority();
                    fan_out(taps, &shared)
                })
                .map_err(|e| Error::Invalid(format!("web thread: {e}")))?;
        }
        let acceptor = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("bodyschema-web".into())
                .spawn(move || {
                    lower_priority();
                    accept(listener, shared)
                })
                .map_err(|e| Error::Invalid(format!("web thread: {e}")))?
        };
        Ok(WebServer {
            addr: local,
            shared,
            acceptor: Some(acceptor),
        })
    }

    /// Where it listens.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Pages following now.
    pub fn clients(&self) -> usize {
        self.shared.pages().len()
    }

    /// What the server has done so far.
    pub fn stats(&self) -> WebStats {
        let s = &self.shared;
        let n = |c: &AtomicU64| c.load(Ordering::Relaxed);
        WebStats {
            connections: n(&s.connections),
            pages: self.clients(),
            requests: s.requests.load(Ordering::SeqCst),
            busy: n(&s.busy),
            evicted: n(&s.evicted),
            forbidden: n(&s.forbidden),
            timed_out: n(&s.timed_out),
            dropped: n(&s.dropped),
        }
    }
}

impl Drop for WebServer {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        for p in self.shared.pages().iter() {
            p.close();
        }
        if let Some(a) = self.acceptor.take() {
            let _ = a.join();
        }
    }
}

/// Wraps each tap as a page message and queues it for every page (a slow page loses its
/// oldest messages, counted).
fn fan_out(taps: mpsc::Receiver<Tap>, shared: &Shared) {
    for tap in taps {
        if shared.stop.load(Ordering::SeqCst) {
            return;
        }
        let mut msg = String::with_capacity(tap.payload.len() + 32);
        msg.push_str("{\"topic\":\"");
        msg.push_str(tap.topic);
        msg.push_str("\",\"data\":");
        msg.push_str(&String::from_utf8_lossy(&tap.payload));
        msg.push('}');
        let msg: Arc<str> = Arc::from(msg);
        let (max, bytes) = (shared.cfg.queue, shared.cfg.queue_bytes);
        let dropped: u64 = shared
            .pages()
            .iter()
            .map(|p| p.push(&msg, max, bytes))
            .sum();
        shared.dropped.fetch_add(dropped, Ordering::Relaxed);
    }
}

fn accept(listener: TcpListener, shared: Arc<Shared>) {
    let (refuse, refused) = mpsc::sync_channel::<TcpStream>(REFUSING);
    let _ = std::thread::Builder::new()
        .name("bodyschema-web-busy".into())
        .spawn(move || refuse_busy(refused));
    while !shared.stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, peer)) => {
                shared.connections.fetch_add(1, Ordering::Relaxed);
                let open = shared.requests.fetch_add(1, Ordering::SeqCst);
                let max = shared.cfg.max_requests;
                // Until the evicted ones have gone the count runs over, by at most the cap.
                if open >= max && !(open < 2 * max && shared.evict_slowest_head()) {
                    shared.requests.fetch_sub(1, Ordering::SeqCst);
                    shared.busy.fetch_add(1, Ordering::Relaxed);
                    shared.log("busy", || {
                        format!(
                            "web: refused {peer} with 503: {} requests are already open",
                            shared.cfg.max_requests
                        )
                    });
                    // Past what the refuser holds, the connection is just closed.
                    let _ = refuse.try_send(stream);
                    continue;
                }
                let slot = RequestSlot(shared.clone());
                // A small stack: a connection holds its buffers on the heap.
                let _ = std::thread::Builder::new()
                    .name("bodyschema-web-conn".into())
                    .stack_size(256 << 10)
                    .spawn(move || {
                        lower_priority();
                        serve(stream, peer, slot)
                    });
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
    }
}

/// Connections past the cap that one thread answers 503 and lingers on at once.
const REFUSING: usize = 256;

/// Answers each connection past the cap 503 and lingers on it (see [`linger`]) for up to a
/// second, all on one thread and without blocking on any: a flood costs one thread.
fn refuse_busy(incoming: mpsc::Receiver<TcpStream>) {
    let body = "too many connections to this server; try again\n";
    let answer = format!(
        "HTTP/1.1 503 Service Unavailable\r\nContent-Type: text/plain\r\nContent-Length: \
         {}\r\nRetry-After: 1\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    let mut held: Vec<(TcpStream, Instant)> = Vec::new();
    let mut sink = [0u8; 4096];
    loop {
        let next = if held.is_empty() {
            incoming.recv().ok()
        } else {
            match incoming.recv_timeout(TICK / 5) {
                Ok(s) => Some(s),
                Err(mpsc::RecvTimeoutError::Timeout) => None,
                Err(mpsc::RecvTimeoutError::Disconnected) => return,
            }
        };
        if let Some(mut s) = next {
            // The answer is small: it fits the socket's buffer at once.
            if s.set_nonblocking(true).is_ok() && s.write_all(answer.as_bytes()).is_ok() {
                let _ = s.shutdown(Shutdown::Write);
                held.push((s, Instant::now()));
            }
        } else if held.is_empty() {
            return;
        }
        held.retain_mut(|(s, since)| {
            if since.elapsed() > Duration::from_secs(1) {
                return false;
            }
            for _ in 0..16 {
                match s.read(&mut sink) {
                    Ok(0) => return false,
                    Ok(_) => {}
                    Err(e) if is_timeout(&e) => return true,
                    Err(_) => return false,
                }
            }
            true
        });
    }
}

/// A request's head, as far as this server reads it.
struct Head {
    method: String,
    path: String,
    host: Option<String>,
    origin: Option<String>,
    upgrade: bool,
    ws_key: Option<String>,
    ws_version: Option<String>,
    body: bool,
    /// Bytes of the head; what follows in the buffer is the client's next bytes.
    len: usize,
}

enum HeadRead {
    Head(Head),
    /// An answer to give instead (a malformed, oversized or late head).
    Refuse(&'static str, &'static str),
    /// The client left, or the server stops.
    Gone,
}

/// Reads until the head is complete, the client leaves, the head is refused or its time is up.
fn read_head(stream: &mut TcpStream, buf: &mut Vec<u8>, sh: &Shared) -> HeadRead {
    let deadline = Instant::now() + sh.cfg.header_timeout;
    let mut chunk = [0u8; 4096];
    loop {
        match parse_head(buf) {
            Ok(Some(h)) => return HeadRead::Head(h),
            Ok(None) if buf.len() >= MAX_HEAD => {
                return HeadRead::Refuse("431 Request Header Fields Too Large", "head too large\n");
            }
            Ok(None) => {}
            Err(()) => return HeadRead::Refuse("400 Bad Request", "bad request\n"),
        }
        if sh.stop.load(Ordering::SeqCst) {
            return HeadRead::Gone;
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return HeadRead::Refuse("408 Request Timeout", "the request head came too slowly\n");
        }
        if stream.set_read_timeout(Some(left.min(TICK * 4))).is_err() {
            return HeadRead::Gone;
        }
        let room = (MAX_HEAD - buf.len()).min(chunk.len());
        match stream.read(&mut chunk[..room]) {
            Ok(0) => return HeadRead::Gone,
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if is_timeout(&e) || e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(_) => return HeadRead::Gone,
        }
    }
}

fn is_timeout(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    )
}

/// The head at the start of `buf`: `Ok(None)` while incomplete, `Err` when malformed.
fn parse_head(buf: &[u8]) -> std::result::Result<Option<Head>, ()> {
    let mut headers = [httparse::EMPTY_HEADER; 64];
    let mut req = httparse::Request::new(&mut headers);
    let len = match req.parse(buf) {
        Ok(httparse::Status::Complete(len)) => len,
        Ok(httparse::Status::Partial) => return Ok(None),
        Err(_) => return Err(()),
    };
    let mut head = Head {
        method: req.method.unwrap_or("").to_string(),
        path: req.path.unwrap_or("").to_string(),
        host: None,
        origin: None,
        upgrade: false,
        ws_key: None,
        ws_version: None,
        body: false,
        len,
    };
    for h in req.headers.iter() {
        let name = h.name.to_ascii_lowercase();
        let read = matches!(
            name.as_str(),
            "host"
                | "origin"
                | "sec-websocket-key"
                | "sec-websocket-version"
                | "upgrade"
                | "content-length"
                | "transfer-encoding"
        );
        if !read {
            continue;
        }
        let value = std::str::from_utf8(h.value).map_err(|_| ())?.trim();
        let once = |slot: &mut Option<String>| {
            // Two of a header that decides access is refused rather than guessed at.
            if slot.replace(value.to_string()).is_some() {
                Err(())
            } else {
                Ok(())
            }
        };
        match name.as_str() {
            "host" => once(&mut head.host)?,
            "origin" => once(&mut head.origin)?,
            "sec-websocket-key" => once(&mut head.ws_key)?,
            "sec-websocket-version" => once(&mut head.ws_version)?,
            "upgrade" => head.upgrade |= value.eq_ignore_ascii_case("websocket"),
            "content-length" => head.body |= value != "0",
            "transfer-encoding" => head.body = true,
            _ => {}
        }
    }
    Ok(Some(head))
}

/// A connection: a request read and answered (the page, the WebSocket, an error status).
fn serve(mut stream: TcpStream, peer: SocketAddr, slot: RequestSlot) {
    let sh = slot.0.clone();
    if stream.set_nonblocking(false).is_err() {
        return;
    }
    let _ = stream.set_nodelay(true);
    let Ok(local) = stream.local_addr() else {
        return;
    };
    let mut buf = Vec::with_capacity(1024);
    let entry = HeadEntry(
        &sh,
        stream.try_clone().ok().map(|c| {
            let id = sh.next_head.fetch_add(1, Ordering::Relaxed);
            sh.heads().push((id, c, peer, Instant::now()));
            id
        }),
    );
    let read = read_head(&mut stream, &mut buf, &sh);
    drop(entry);
    let head = match read {
        HeadRead::Head(h) => h,
        HeadRead::Gone => return,
        HeadRead::Refuse(status, body) => {
            if status.starts_with("408") {
                sh.timed_out.fetch_add(1, Ordering::Relaxed);
                sh.log("head timeout", || {
                    format!(
                        "web: closed {peer}: its request head took over {:?}",
                        sh.cfg.header_timeout
                    )
                });
            }
            return answer(&mut stream, &sh, Reply::text(status, body));
        }
    };
    let head_only = head.method == "HEAD";
    let refuse = |stream: &mut TcpStream, status: &str, body: &str| {
        let r = Reply::text(status, body);
        answer(stream, &sh, Reply { head_only, ..r })
    };
    let Some(host) = head.host.as_deref() else {
        return refuse(&mut stream, "400 Bad Request", "a request names its Host\n");
    };
    if !sh.gate.host_ok(host, local) {
        sh.forbidden.fetch_add(1, Ordering::Relaxed);
        sh.log("forbidden host", || {
            format!(
                "web: refused {peer} with 403: Host '{}' is not this server",
                clip(host)
            )
        });
        let why = format!(
            "Host '{}' is not this server's address (serve --web-allow-host names others)\n",
            clip(host)
        );
        return refuse(&mut stream, "403 Forbidden", &why);
    }
    if let Some(origin) = head.origin.as_deref()
        && !sh.gate.origin_ok(origin, host)
    {
        sh.forbidden.fetch_add(1, Ordering::Relaxed);
        sh.log("forbidden origin", || {
            format!(
                "web: refused {peer} with 403: Origin '{}' is another site",
                clip(origin)
            )
        });
        let why = format!(
            "Origin '{}' is not this server (serve --web-allow-origin allows others)\n",
            clip(origin)
        );
        return refuse(&mut stream, "403 Forbidden", &why);
    }
    if head.method != "GET" && !head_only {
        let r = Reply::text("405 Method Not Allowed", "only GET\n");
        let extra = "Allow: GET, HEAD\r\n";
        return answer(&mut stream, &sh, Reply { extra, ..r });
    }
    if head.body {
        return refuse(
            &mut stream,
            "413 Content Too Large",
            "a GET takes no body\n",
        );
    }
    let path = head.path.split('?').next().unwrap_or("");
    match (path, head.upgrade) {
        ("/ws", true) if !head_only => {
            let extra = buf.split_off(head.len);
            websocket(stream, peer, slot, &head, extra);
        }
        ("/ws", _) => refuse(&mut stream, "426 Upgrade Required", "/ws is a WebSocket\n"),
        ("/" | "/index.html", _) => {
            let page = Reply {
                status: "200 OK",
                kind: "text/html; charset=utf-8",
                body: sh.page.as_bytes(),
                extra: "",
                head_only,
            };
            answer(&mut stream, &sh, page)
        }
        _ => refuse(&mut stream, "404 Not Found", "not found\n"),
    }
}

/// A response to write.
struct Reply<'a> {
    status: &'a str,
    kind: &'a str,
    body: &'a [u8],
    /// Headers beside the usual ones, each ending in CRLF.
    extra: &'a str,
    /// For a HEAD: the head alone.
    head_only: bool,
}

impl<'a> Reply<'a> {
    fn text(status: &'a str, body: &'a str) -> Reply<'a> {
        Reply {
            status,
            kind: "text/plain; charset=utf-8",
            body: body.as_bytes(),
            extra: "",
            head_only: false,
        }
    }
}

/// Writes a whole response, then closes without resetting it (see [`linger`]).
fn answer(stream: &mut TcpStream, sh: &Shared, r: Reply) {
    let head = format!(
        "HTTP/1.1 {}\r\nContent-Type: {}\r\nContent-Length: {}\r\n\
         Cache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\n{}\
         Connection: close\r\n\r\n",
        r.status,
        r.kind,
        r.body.len(),
        r.extra
    );
    let until = Instant::now() + SEND_WITHIN;
    let body = if r.head_only { &[][..] } else { r.body };
    let sent = write_by(stream, sh, head.as_bytes(), until)
        .and_then(|()| write_by(stream, sh, body, until));
    if sent.is_ok() {
        linger(stream);
    }
}

/// Writes all of `data` by `until`, each write making progress within the write timeout.
fn write_by(
    stream: &mut TcpStream,
    sh: &Shared,
    mut data: &[u8],
    until: Instant,
) -> std::io::Result<()> {
    while !data.is_empty() {
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() || sh.stop.load(Ordering::SeqCst) {
            return Err(std::io::ErrorKind::TimedOut.into());
        }
        stream.set_write_timeout(Some(left.min(sh.cfg.write_timeout)))?;
        match stream.write(data) {
            Ok(0) => return Err(std::io::ErrorKind::WriteZero.into()),
            Ok(n) => data = &data[n..],
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => {
                if is_timeout(&e) {
                    sh.timed_out.fetch_add(1, Ordering::Relaxed);
                }
                return Err(e);
            }
        }
    }
    Ok(())
}

/// Ends the response: shuts the socket for writing (the client sees the end after the last
/// byte), then reads and drops what the client still sends until it closes, for at most
/// [`LINGER`] and [`LINGER_BYTES`]. Closing with unread bytes would reset the connection and
/// could throw away the end of the response before the client read it.
fn linger(stream: &mut TcpStream) {
    let _ = stream.flush();
    if stream.shutdown(Shutdown::Write).is_err() {
        return;
    }
    let until = Instant::now() + LINGER;
    let mut sink = [0u8; 8192];
    let mut read = 0;
    while read < LINGER_BYTES {
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() || stream.set_read_timeout(Some(left)).is_err() {
            return;
        }
        match stream.read(&mut sink) {
            Ok(0) | Err(_) => return,
            Ok(n) => read += n,
        }
    }
}

/// Upgrades the connection to a page's WebSocket, taking a page slot, and streams to it.
fn websocket(
    mut stream: TcpStream,
    peer: SocketAddr,
    request: RequestSlot,
    head: &Head,
    extra: Vec<u8>,
) {
    let sh = request.0.clone();
    let (Some(key), Some("13")) = (head.ws_key.as_deref(), head.ws_version.as_deref()) else {
        let why = "a WebSocket upgrade needs Sec-WebSocket-Key and Sec-WebSocket-Version: 13\n";
        return answer(&mut stream, &sh, Reply::text("400 Bad Request", why));
    };
    let page = Arc::new(Page {
        queue: Mutex::default(),
        ready: Condvar::new(),
    });
    {
        let mut pages = sh.pages();
        if pages.len() >= sh.cfg.max_pages {
            drop(pages);
            sh.busy.fetch_add(1, Ordering::Relaxed);
            sh.log("busy pages", || {
                format!(
                    "web: refused {peer} with 503: {} pages already follow",
                    sh.cfg.max_pages
                )
            });
            let why = "too many pages follow this service\n";
            return answer(
                &mut stream,
                &sh,
                Reply::text("503 Service Unavailable", why),
            );
        }
        pages.push(page.clone());
    }
    let slot = PageSlot {
        shared: sh.clone(),
        page,
    };
    // A page holds its own slot from here, not a request's.
    drop(request);
    let accept = tungstenite::handshake::derive_accept_key(key.as_bytes());
    let reply = format!(
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Accept: {accept}\r\n\r\n"
    );
    if write_by(
        &mut stream,
        &sh,
        reply.as_bytes(),
        Instant::now() + sh.cfg.write_timeout,
    )
    .is_err()
        || stream.set_nonblocking(true).is_err()
    {
        return;
    }
    let config = tungstenite::protocol::WebSocketConfig::default()
        .read_buffer_size(4096)
        .write_buffer_size(0)
        .max_write_buffer_size(256 << 10)
        .max_message_size(Some(64 << 10))
        .max_frame_size(Some(64 << 10));
    let mut ws = tungstenite::WebSocket::from_partially_read(
        stream,
        extra,
        tungstenite::protocol::Role::Server,
        Some(config),
    );
    if let Err(why) = stream_to(&mut ws, &slot) {
        sh.timed_out.fetch_add(1, Ordering::Relaxed);
        sh.log(why, || format!("web: closed the page at {peer}: {why}"));
    }
    let _ = ws.close(None);
    let _ = ws.flush();
    let _ = ws.get_mut().shutdown(Shutdown::Both);
}

/// A page's loop: its queued messages out, its frames in (pongs, a close), until it leaves,
/// fails, stalls or is silent too long (`Err` says which of the last two).
fn stream_to(
    ws: &mut tungstenite::WebSocket<TcpStream>,
    slot: &PageSlot,
) -> std::result::Result<(), &'static str> {
    use tungstenite::Error as E;
    let cfg = &slot.shared.cfg;
    let ping_every = cfg.idle_timeout / 3;
    let mut heard = Instant::now();
    let mut pinged = Instant::now();
    // Since when the socket has had bytes it did not take.
    let mut unsent: Option<Instant> = None;
    loop {
        // What the page sent: nothing is expected but pongs and a close, read to notice both.
        for _ in 0..64 {
            match ws.read() {
                Ok(_) => heard = Instant::now(),
                Err(E::Io(e)) if is_timeout(&e) => break,
                Err(_) => return Ok(()),
            }
        }
        if let Some(since) = unsent {
            match ws.flush() {
                Ok(()) => unsent = None,
                Err(E::Io(e)) if is_timeout(&e) => {
                    if since.elapsed() > cfg.write_timeout {
                        return Err("it stopped reading");
                    }
                }
                Err(_) => return Ok(()),
            }
        }
        if heard.elapsed() > cfg.idle_timeout {
            return Err("it was silent past the idle timeout");
        }
        if pinged.elapsed() > ping_every && heard.elapsed() > ping_every {
            pinged = Instant::now();
            match ws.write(tungstenite::Message::Ping(Default::default())) {
                Ok(()) => {}
                Err(E::Io(e)) if is_timeout(&e) => {}
                Err(E::WriteBufferFull(_)) => return Err("it stopped reading"),
                Err(_) => return Ok(()),
            }
            unsent.get_or_insert_with(Instant::now);
        }
        // While the socket is behind, messages wait in the queue, which drops the oldest.
        if unsent.is_some() {
            std::thread::sleep(TICK / 2);
            if slot.shared.stop.load(Ordering::SeqCst) {
                return Ok(());
            }
            continue;
        }
        let Some(msgs) = slot.page.take(TICK) else {
            return Ok(());
        };
        if msgs.is_empty() {
            continue;
        }
        let mut msgs = msgs.into_iter();
        while let Some(m) = msgs.next() {
            match ws.write(tungstenite::Message::text(m.as_ref())) {
                Ok(()) => {}
                Err(E::Io(e)) if is_timeout(&e) => {
                    // The socket is full: the rest waits in the queue, oldest dropped first.
                    let dropped = slot
                        .page
                        .put_back(msgs.collect(), cfg.queue, cfg.queue_bytes);
                    slot.shared.dropped.fetch_add(dropped, Ordering::Relaxed);
                    break;
                }
                Err(E::WriteBufferFull(_)) => return Err("it stopped reading"),
                Err(_) => return Ok(()),
            }
        }
        match ws.flush() {
            Ok(()) => {}
            Err(E::Io(e)) if is_timeout(&e) => unsent = Some(Instant::now()),
            Err(_) => return Ok(()),
        }
    }
}
