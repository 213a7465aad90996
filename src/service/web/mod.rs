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
//!
//! - `gate`: the `Host` and `Origin` a request must name;
//! - `pages`: what the threads share, and the slots that give places back;
//! - `http`: accepting, reading a head, answering, lingering;
//! - `socket`: a page's WebSocket.

mod gate;
mod http;
mod pages;
mod socket;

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

use gate::*;
use http::*;
use pages::*;
#[allow(unused_imports)]
use socket::*;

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
