//! The live page (`serve --web`): plain HTTP serves the 3D view of the service's robot at `/`,
//! and a WebSocket at `/ws` carries every trajectory sample the service publishes and every
//! joint state it accepts, so that the robot on the page moves as it is commanded.
//!
//! Each WebSocket message is `{"topic": "trajectory" | "joint_states", "data": <the message as
//! on the Zenoh key>}`. The server only sends; what a page sends is read and ignored.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::server::Tap;
use crate::{Error, Result};

/// Most pages following at once; a further one is refused with 503.
pub const MAX_CLIENTS: usize = 32;
/// Most bytes of a request's head.
const MAX_HEAD: usize = 16 << 10;
/// Messages queued for a slow page before it is dropped.
const QUEUE: usize = 4096;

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

type Clients = Arc<Mutex<Vec<mpsc::SyncSender<Arc<str>>>>>;

/// The running web server. Dropped, it stops accepting and closes every page's socket.
pub struct WebServer {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    clients: Clients,
    acceptor: Option<std::thread::JoinHandle<()>>,
}

impl WebServer {
    /// Serves `page` at `addr` (port 0: any free port) and forwards `taps` to every page
    /// connected to `/ws`.
    pub fn start(addr: &str, page: String, taps: mpsc::Receiver<Tap>) -> Result<WebServer> {
        let listener = TcpListener::bind(addr)
            .map_err(|e| Error::Invalid(format!("--web {addr}: cannot listen: {e}")))?;
        let local = listener
            .local_addr()
            .map_err(|e| Error::Invalid(format!("--web {addr}: {e}")))?;
        listener
            .set_nonblocking(true)
            .map_err(|e| Error::Invalid(format!("--web {addr}: {e}")))?;
        let stop = Arc::new(AtomicBool::new(false));
        let clients: Clients = Arc::default();
        let page: Arc<str> = Arc::from(page);
        {
            let clients = clients.clone();
            std::thread::Builder::new()
                .name("bodyschema-web-fanout".into())
                .spawn(move || fan_out(taps, clients))
                .map_err(|e| Error::Invalid(format!("web thread: {e}")))?;
        }
        let acceptor = {
            let (stop, clients) = (stop.clone(), clients.clone());
            std::thread::Builder::new()
                .name("bodyschema-web".into())
                .spawn(move || accept(listener, page, clients, stop))
                .map_err(|e| Error::Invalid(format!("web thread: {e}")))?
        };
        Ok(WebServer {
            addr: local,
            stop,
            clients,
            acceptor: Some(acceptor),
        })
    }

    /// Where it listens.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Pages following now.
    pub fn clients(&self) -> usize {
        self.clients.lock().expect("clients lock").len()
    }
}

impl Drop for WebServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.clients.lock().expect("clients lock").clear();
        if let Some(a) = self.acceptor.take() {
            let _ = a.join();
        }
    }
}

/// Wraps each tap as a page message and queues it for every page; a page whose queue is full
/// (it stopped reading) is dropped.
fn fan_out(taps: mpsc::Receiver<Tap>, clients: Clients) {
    for tap in taps {
        let mut msg = String::with_capacity(tap.payload.len() + 32);
        msg.push_str("{\"topic\":\"");
        msg.push_str(tap.topic);
        msg.push_str("\",\"data\":");
        msg.push_str(&String::from_utf8_lossy(&tap.payload));
        msg.push('}');
        let msg: Arc<str> = Arc::from(msg);
        clients
            .lock()
            .expect("clients lock")
            .retain(|c| c.try_send(msg.clone()).is_ok());
    }
}

fn accept(listener: TcpListener, page: Arc<str>, clients: Clients, stop: Arc<AtomicBool>) {
    while !stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, _)) => {
                let (page, clients, stop) = (page.clone(), clients.clone(), stop.clone());
                let _ = std::thread::Builder::new()
                    .name("bodyschema-web-conn".into())
                    .spawn(move || {
                        let _ = serve(stream, &page, &clients, &stop);
                    });
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
}

fn respond(stream: &mut TcpStream, status: &str, kind: &str, body: &[u8]) -> std::io::Result<()> {
    write!(
        stream,
        "HTTP/1.1 {status}\r\nContent-Type: {kind}\r\nContent-Length: {}\r\n\
         Cache-Control: no-store\r\nConnection: close\r\n\r\n",
        body.len()
    )?;
    stream.write_all(body)?;
    stream.flush()
}

/// One connection: the page, the WebSocket, or an error status.
fn serve(
    mut stream: TcpStream,
    page: &str,
    clients: &Clients,
    stop: &AtomicBool,
) -> std::io::Result<()> {
    stream.set_nonblocking(false)?;
    stream.set_read_timeout(Some(Duration::from_secs(10)))?;
    // The head is peeked, not read, so that the WebSocket handshake can read it again.
    let mut head = vec![0u8; MAX_HEAD];
    let (method, path, upgrade, len) = loop {
        let n = stream.peek(&mut head)?;
        let mut headers = [httparse::EMPTY_HEADER; 64];
        let mut req = httparse::Request::new(&mut headers);
        match req.parse(&head[..n]) {
            Ok(httparse::Status::Complete(len)) => {
                let upgrade = req.headers.iter().any(|h| {
                    h.name.eq_ignore_ascii_case("upgrade")
                        && String::from_utf8_lossy(h.value).eq_ignore_ascii_case("websocket")
                });
                break (
                    req.method.unwrap_or("").to_string(),
                    req.path.unwrap_or("").to_string(),
                    upgrade,
                    len,
                );
            }
            Ok(httparse::Status::Partial) if n < MAX_HEAD && n > 0 => {
                std::thread::sleep(Duration::from_millis(5));
            }
            _ => {
                return respond(
                    &mut stream,
                    "400 Bad Request",
                    "text/plain",
                    b"bad request\n",
                );
            }
        }
    };
    let path = path.split('?').next().unwrap_or("");
    if !(path == "/ws" && upgrade) {
        // Read the head the peek saw, so that closing the socket does not reset it.
        stream.read_exact(&mut head[..len])?;
    }
    if method != "GET" {
        return respond(
            &mut stream,
            "405 Method Not Allowed",
            "text/plain",
            b"only GET\n",
        );
    }
    match (path, upgrade) {
        ("/ws", true) => {
            let (tx, rx) = mpsc::sync_channel::<Arc<str>>(QUEUE);
            {
                let mut c = clients.lock().expect("clients lock");
                if c.len() >= MAX_CLIENTS {
                    drop(c);
                    return respond(
                        &mut stream,
                        "503 Service Unavailable",
                        "text/plain",
                        b"too many pages follow this service\n",
                    );
                }
                c.push(tx);
            }
            let mut ws = match tungstenite::accept(stream) {
                Ok(ws) => ws,
                Err(_) => return Ok(()),
            };
            let _ = ws
                .get_mut()
                .set_read_timeout(Some(Duration::from_millis(50)));
            let _ = ws.get_mut().set_nodelay(true);
            while !stop.load(Ordering::SeqCst) {
                match rx.recv_timeout(Duration::from_millis(50)) {
                    Ok(msg) => {
                        if ws.send(tungstenite::Message::text(msg.as_ref())).is_err() {
                            break;
                        }
                    }
                    Err(mpsc::RecvTimeoutError::Timeout) => {
                        // Reading answers pings and notices a page that closed.
                        match ws.read() {
                            Ok(_) => {}
                            Err(tungstenite::Error::Io(e))
                                if matches!(
                                    e.kind(),
                                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                                ) => {}
                            Err(_) => break,
                        }
                    }
                    Err(mpsc::RecvTimeoutError::Disconnected) => break,
                }
            }
            let _ = ws.close(None);
            Ok(())
        }
        ("/ws", false) => respond(
            &mut stream,
            "426 Upgrade Required",
            "text/plain",
            b"/ws is a WebSocket\n",
        ),
        ("/" | "/index.html", _) => respond(
            &mut stream,
            "200 OK",
            "text/html; charset=utf-8",
            page.as_bytes(),
        ),
        _ => respond(&mut stream, "404 Not Found", "text/plain", b"not found\n"),
    }
}
