//! The live page's web server (`serve --web`) under the attacks of a hostile network peer: heads
//! left half sent or sent a byte at a time, pages that stop reading, pages that come and go while
//! nothing is streamed, other sites' origins and other hosts' names, pipelined requests and
//! bodies. The server runs in this process on its own port (the binary for `serve --web`'s
//! own flags), fed by a tap channel of its own, with short timeouts where a test waits on them.
#![cfg(feature = "service")]

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use bodyschema::service::server::Tap;
use bodyschema::service::web::{WebConfig, WebServer};
use tungstenite::client::IntoClientRequest;

fn start(cfg: WebConfig, page: String) -> (WebServer, mpsc::SyncSender<Tap>) {
    let (tx, rx) = mpsc::sync_channel(1 << 16);
    (
        WebServer::start_with("127.0.0.1:0", page, rx, cfg).unwrap(),
        tx,
    )
}

/// Waits up to `within` for `ok`; false if it never held.
fn eventually(within: Duration, mut ok: impl FnMut() -> bool) -> bool {
    let t = Instant::now();
    while t.elapsed() < within {
        if ok() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    ok()
}

/// A response read to its end: status code, headers, body, and whether the connection was
/// reset before the end.
struct Response {
    status: u16,
    head: String,
    body: Vec<u8>,
    reset: bool,
}

impl Response {
    fn content_length(&self) -> usize {
        self.head
            .lines()
            .find_map(|l| {
                let (n, v) = l.split_once(':')?;
                n.eq_ignore_ascii_case("content-length")
                    .then(|| v.trim().parse().unwrap())
            })
            .expect("a Content-Length")
    }
}

/// Sends `request` (raw bytes) and reads until the server closes.
fn exchange(addr: SocketAddr, request: &[u8], pause: Duration) -> Response {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    s.write_all(request).unwrap();
    // The server has written (and closed) by the time this client reads.
    std::thread::sleep(pause);
    let mut all = Vec::new();
    let mut chunk = [0u8; 65536];
    let reset = loop {
        match s.read(&mut chunk) {
            Ok(0) => break false,
            Ok(n) => all.extend_from_slice(&chunk[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => break true,
            Err(e) => panic!("reading the response: {e}"),
        }
    };
    let end = all
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .unwrap_or_else(|| panic!("no response head in {:?}", String::from_utf8_lossy(&all)));
    let head = String::from_utf8_lossy(&all[..end]).into_owned();
    let status = head.split(' ').nth(1).unwrap().parse().unwrap();
    Response {
        status,
        head,
        body: all[end + 4..].to_vec(),
        reset,
    }
}

fn get(addr: SocketAddr, host: &str, extra: &str) -> Response {
    let req = format!("GET / HTTP/1.1\r\nHost: {host}\r\n{extra}Connection: close\r\n\r\n");
    exchange(addr, req.as_bytes(), Duration::ZERO)
}

/// Opens `/ws` with these extra headers; the status when refused.
fn open_ws(
    addr: SocketAddr,
    headers: &[(&str, &str)],
) -> Result<tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>, u16> {
    let mut req = format!("ws://{addr}/ws").into_client_request().unwrap();
    for (k, v) in headers {
        req.headers_mut().insert(
            tungstenite::http::HeaderName::from_bytes(k.as_bytes()).unwrap(),
            tungstenite::http::HeaderValue::from_str(v).unwrap(),
        );
    }
    match tungstenite::connect(req) {
        Ok((ws, _)) => Ok(ws),
        Err(tungstenite::Error::Http(r)) => Err(r.status().as_u16()),
        Err(e) => panic!("/ws: {e}"),
    }
}

fn threads() -> usize {
    status_field("Threads:")
}

/// A `/proc/self/status` field (kB for sizes).
fn status_field(name: &str) -> usize {
    let s = std::fs::read_to_string("/proc/self/status").unwrap();
    s.lines()
        .find_map(|l| l.strip_prefix(name))
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn incomplete_and_slow_request_heads_are_let_go() {
    let cfg = WebConfig {
        header_timeout: Duration::from_secs(1),
        ..Default::default()
    };
    let (web, _tx) = start(cfg, "<html>page</html>".into());
    let addr = web.local_addr();
    let threads0 = threads();
    // 1,500 connections that send half a head and close: each is let go at its end of file
    // (or refused at the cap), none is read again and again.
    let t = Instant::now();
    for _ in 0..1500 {
        let mut s = TcpStream::connect(addr).unwrap();
        let _ = s.write_all(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUser-Ag");
    }
    assert!(
        eventually(Duration::from_secs(10), || {
            let s = web.stats();
            s.connections == 1500 && s.requests == 0
        }),
        "connections still held after their clients left: {:?}",
        web.stats()
    );
    assert!(
        eventually(Duration::from_secs(5), || threads() <= threads0 + 2),
        "{} threads before, {} after",
        threads0,
        threads()
    );
    let half_heads_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let r = get(addr, &addr.to_string(), "");
    let get_ms = t.elapsed().as_secs_f64() * 1e3;
    assert_eq!(r.status, 200, "{}", r.head);
    assert!(
        get_ms < 1000.0,
        "GET / took {get_ms:.0} ms after the half heads"
    );

    // 50 clients sending their head a byte every 100 ms: each is answered 408 once the header
    // timeout is up, or 503 at once past the cap, and closed.
    let stop = Arc::new(AtomicBool::new(false));
    let slow: Vec<_> = (0..50)
        .map(|_| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut s = TcpStream::connect(addr).unwrap();
                s.set_read_timeout(Some(Duration::from_millis(100)))
                    .unwrap();
                let t = Instant::now();
                let head = b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ".repeat(10);
                let mut got = Vec::new();
                let mut buf = [0u8; 1024];
                for b in head.iter().cycle() {
                    if stop.load(Ordering::SeqCst) {
                        return (None, t.elapsed());
                    }
                    if got.is_empty() && s.write_all(&[*b]).is_err() {
                        break;
                    }
                    match s.read(&mut buf) {
                        Ok(0) => break,
                        Ok(n) => got.extend_from_slice(&buf[..n]),
                        Err(e)
                            if matches!(
                                e.kind(),
                                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                            ) => {}
                        Err(_) => break,
                    }
                }
                let text = String::from_utf8_lossy(&got).into_owned();
                (Some(text), t.elapsed())
            })
        })
        .collect();
    std::thread::sleep(Duration::from_secs(5));
    stop.store(true, Ordering::SeqCst);
    let mut statuses = std::collections::BTreeMap::new();
    for h in slow {
        let (answer, after) = h.join().unwrap();
        let answer =
            answer.unwrap_or_else(|| panic!("a slow client was still open after {after:?}"));
        let status = answer.get(9..12).unwrap_or("none").to_string();
        assert!(
            status == "408" || status == "503",
            "a slow client got {answer:?}"
        );
        *statuses.entry(status).or_insert(0) += 1;
    }
    let stats = web.stats();
    assert!(stats.timed_out >= 1 && stats.busy >= 1, "{stats:?}");
    assert!(eventually(Duration::from_secs(5), || web.stats().requests == 0));
    let r = get(addr, &addr.to_string(), "");
    assert_eq!(r.status, 200, "after the slow heads: {}", r.head);
    println!(
        "1,500 half heads let go in {half_heads_s:.1} s, GET / after them in {get_ms:.0} ms; 50 \
         slow heads answered {statuses:?}; {stats:?}"
    );
}

#[test]
fn pages_that_stop_reading_lose_old_messages_and_are_closed() {
    let cfg = WebConfig {
        write_timeout: Duration::from_secs(1),
        ..Default::default()
    };
    let (web, tx) = start(cfg, "page".into());
    let addr = web.local_addr();
    let rss0 = status_field("VmRSS:");
    // Six pages that never read, one that does.
    let stalled: Vec<_> = (0..6).map(|_| open_ws(addr, &[]).unwrap()).collect();
    let mut reader = open_ws(addr, &[]).unwrap();
    assert!(eventually(Duration::from_secs(5), || web.clients() == 7));
    let done = Arc::new(AtomicBool::new(false));
    let read = {
        let done = done.clone();
        std::thread::spawn(move || {
            if let tungstenite::stream::MaybeTlsStream::Plain(s) = reader.get_mut() {
                s.set_read_timeout(Some(Duration::from_millis(100)))
                    .unwrap();
            }
            let mut n = 0u64;
            loop {
                match reader.read() {
                    Ok(m) => n += u64::from(m.is_text()),
                    Err(tungstenite::Error::Io(e))
                        if e.kind() == std::io::ErrorKind::WouldBlock
                            || e.kind() == std::io::ErrorKind::TimedOut =>
                    {
                        if done.load(Ordering::SeqCst) {
                            return n;
                        }
                    }
                    Err(e) => panic!("the reading page: {e}"),
                }
            }
        })
    };
    // Joint states of 60 kB each (as padded ones were forwarded before), 1,000 a second for 3 s:
    // 180 MB for each page that keeps none of it.
    let pad = " ".repeat(60_000);
    let payload: Arc<[u8]> =
        Arc::from(format!("{{\"name\":[\"j\"],{pad}\"position_rad\":[0.1]}}").into_bytes());
    let mut rss_max = rss0;
    let t = Instant::now();
    let mut sent = 0;
    while t.elapsed() < Duration::from_secs(3) {
        for _ in 0..10 {
            tx.send(Tap {
                topic: "joint_states",
                payload: payload.clone(),
            })
            .unwrap();
            sent += 1;
        }
        std::thread::sleep(Duration::from_millis(10));
        rss_max = rss_max.max(status_field("VmRSS:"));
    }
    done.store(true, Ordering::SeqCst);
    let received = read.join().unwrap();
    // It may lose some in bursts (its queue holds about 17 of these), not the stream.
    assert!(
        received * 4 > sent,
        "the reading page got {received} of {sent}"
    );
    assert!(
        eventually(Duration::from_secs(5), || web.clients() == 0),
        "stalled pages still follow: {:?}",
        web.stats()
    );
    let stats = web.stats();
    assert!(stats.dropped > 0, "{stats:?}");
    assert!(stats.timed_out >= 6, "{stats:?}");
    let grew_mb = (rss_max.saturating_sub(rss0)) as f64 / 1024.0;
    // Each stalled page holds at most its queue (1 MiB) and its socket's write buffer (256 KiB).
    assert!(
        grew_mb < 64.0,
        "RSS grew by {grew_mb:.0} MB under six stalled pages"
    );
    drop(stalled);
    println!(
        "six stalled pages, {sent} messages of 60 kB: RSS grew by at most {grew_mb:.1} MB; \
         {stats:?}"
    );
}

#[test]
fn pages_that_close_free_their_slot_while_nothing_is_streamed() {
    let cfg = WebConfig {
        max_pages: 4,
        ..Default::default()
    };
    let (web, _tx) = start(cfg, "page".into());
    let addr = web.local_addr();
    for i in 0..40 {
        let mut ws = open_ws(addr, &[]).unwrap_or_else(|s| panic!("page {i}: {s}"));
        if i % 2 == 0 {
            ws.close(None).unwrap();
            let _ = ws.flush();
            while ws.read().is_ok() {}
        }
        // Odd ones just drop the socket, without a close frame.
        drop(ws);
        assert!(
            eventually(Duration::from_secs(2), || web.clients() < 4),
            "page {i}: slots not freed: {:?}",
            web.stats()
        );
    }
    assert!(eventually(Duration::from_secs(2), || web.clients() == 0));
    // The cap itself holds: a fifth page at once gets 503.
    let held: Vec<_> = (0..4).map(|_| open_ws(addr, &[]).unwrap()).collect();
    assert_eq!(open_ws(addr, &[]).err(), Some(503));
    drop(held);
    assert!(eventually(Duration::from_secs(2), || web.clients() == 0));
    assert!(open_ws(addr, &[]).is_ok());
}

#[test]
fn other_sites_origins_and_other_hosts_names_are_refused() {
    let cfg = WebConfig {
        allow_origins: vec!["http://Robot-UI.example:3000/".into()],
        allow_hosts: vec!["robot.lab".into(), "cell.lab:9".into()],
        ..Default::default()
    };
    let (web, _tx) = start(cfg, "<html>page</html>".into());
    let addr = web.local_addr();
    let port = addr.port();
    let own = format!("http://127.0.0.1:{port}");
    let local = format!("http://localhost:{port}");
    // The WebSocket: the page's own origin and the allowed one, or none (not a browser).
    assert!(open_ws(addr, &[("Origin", &own)]).is_ok());
    assert!(open_ws(addr, &[]).is_ok());
    assert!(open_ws(addr, &[("Origin", "http://robot-ui.example:3000")]).is_ok());
    assert!(
        open_ws(
            addr,
            &[("Host", &format!("localhost:{port}")), ("Origin", &local)]
        )
        .is_ok()
    );
    for origin in [
        "http://evil.example",
        "null",
        "file://",
        "https://127.0.0.1",
        &format!("http://127.0.0.1:{}", port.wrapping_add(1)),
        "http://robot-ui.example:3001",
        "http://127.0.0.1:1@evil.example",
    ] {
        assert_eq!(
            open_ws(addr, &[("Origin", origin)]).err(),
            Some(403),
            "Origin {origin}"
        );
    }
    // The same origin under another name is another origin.
    assert_eq!(
        open_ws(
            addr,
            &[("Host", &format!("localhost:{port}")), ("Origin", &own)]
        )
        .err(),
        Some(403)
    );
    // Host: this server's address, localhost's names for it, or an allowed name.
    for host in [
        format!("127.0.0.1:{port}"),
        format!("localhost:{port}"),
        format!("LOCALHOST:{port}"),
        format!("[::1]:{port}"),
        "robot.lab".into(),
        format!("robot.lab:{port}"),
        "cell.lab:9".into(),
    ] {
        let r = get(addr, &host, "");
        assert_eq!(r.status, 200, "Host {host}: {}", r.head);
    }
    for host in [
        "evil.example".to_string(),
        format!("evil.example:{port}"),
        format!("127.0.0.1:{}", port.wrapping_add(1)),
        "127.0.0.1".into(),
        "cell.lab".into(),
        format!("127.0.0.2:{port}"),
        "".into(),
        "robot.lab/x".into(),
    ] {
        let r = get(addr, &host, "");
        assert_eq!(r.status, 403, "Host {host}: {}", r.head);
    }
    let r = get(addr, &format!("evil.example:{port}"), "");
    assert!(String::from_utf8_lossy(&r.body).contains("evil.example"));
    // A page loaded from another site cannot fetch this one either.
    let r = get(addr, &addr.to_string(), "Origin: http://evil.example\r\n");
    assert_eq!(r.status, 403);
    let r = exchange(
        addr,
        b"GET / HTTP/1.1\r\nConnection: close\r\n\r\n",
        Duration::ZERO,
    );
    assert_eq!(r.status, 400, "no Host: {}", r.head);
    let r = exchange(
        addr,
        format!("GET / HTTP/1.1\r\nHost: {addr}\r\nHost: evil.example\r\n\r\n").as_bytes(),
        Duration::ZERO,
    );
    assert_eq!(r.status, 400, "two Hosts: {}", r.head);
    assert!(web.stats().forbidden >= 17, "{:?}", web.stats());

    // Allowances that are not an origin or a host are refused, naming them.
    for (origins, hosts, bad) in [
        (vec!["evil.example"], vec![], "evil.example"),
        (
            vec!["http://a.example/path"],
            vec![],
            "http://a.example/path",
        ),
        (vec!["ftp://a.example"], vec![], "ftp://a.example"),
        (vec![], vec!["a b"], "a b"),
        (vec![], vec!["a.example:99999"], "a.example:99999"),
    ] {
        let (_tx, rx) = mpsc::sync_channel(1);
        let cfg = WebConfig {
            allow_origins: origins.iter().map(|s| s.to_string()).collect(),
            allow_hosts: hosts.iter().map(|s| s.to_string()).collect(),
            ..Default::default()
        };
        let e = WebServer::start_with("127.0.0.1:0", String::new(), rx, cfg)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains(&format!("'{bad}'")), "{e}");
    }
}

#[test]
fn a_pipelined_request_or_a_body_does_not_cut_the_page_off() {
    // The size of the iCub's live page.
    let page = format!("<html>{}</html>", "x".repeat(705_919 - 13));
    let (web, _tx) = start(WebConfig::default(), page.clone());
    let addr = web.local_addr();
    let get = format!("GET / HTTP/1.1\r\nHost: {addr}\r\n\r\n");
    let cases: Vec<(&str, Vec<u8>, u16)> = vec![
        ("two pipelined GETs", format!("{get}{get}").into_bytes(), 200),
        (
            "a GET and garbage",
            [get.as_bytes(), &vec![b'z'; 200_000]].concat(),
            200,
        ),
        (
            "a POST with a body",
            [
                format!("POST / HTTP/1.1\r\nHost: {addr}\r\nContent-Length: 300000\r\n\r\n")
                    .as_bytes(),
                &vec![b'a'; 300_000],
            ]
            .concat(),
            405,
        ),
        (
            "a GET with a body",
            [
                format!("GET / HTTP/1.1\r\nHost: {addr}\r\nContent-Length: 50000\r\n\r\n")
                    .as_bytes(),
                &vec![b'a'; 50_000],
            ]
            .concat(),
            413,
        ),
        (
            "a chunked GET",
            format!("GET / HTTP/1.1\r\nHost: {addr}\r\nTransfer-Encoding: chunked\r\n\r\n5\r\nhello\r\n0\r\n\r\n")
                .into_bytes(),
            413,
        ),
        (
            "a HEAD",
            format!("HEAD / HTTP/1.1\r\nHost: {addr}\r\n\r\n").into_bytes(),
            200,
        ),
    ];
    for (what, request, status) in cases {
        // Reading late: the server has long written and shut down by then.
        let r = exchange(addr, &request, Duration::from_millis(300));
        assert_eq!(r.status, status, "{what}: {}", r.head);
        assert!(!r.reset, "{what}: reset after {} bytes", r.body.len());
        if what == "a HEAD" {
            assert_eq!(r.content_length(), page.len());
            assert!(r.body.is_empty(), "{what}: a body");
        } else {
            assert_eq!(r.body.len(), r.content_length(), "{what}: cut off");
        }
        if status == 200 && what != "a HEAD" {
            assert_eq!(r.body, page.as_bytes(), "{what}");
        }
    }
}

/// `serve --web` with a bare port listens on 127.0.0.1 only; other origins are refused and
/// logged (clipped); a bad `--web-allow-origin` is refused naming it.
#[test]
fn serve_web_listens_on_loopback_and_checks_origins() {
    use std::io::{BufRead, BufReader};
    let free = || {
        std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    };
    let (zport, wport) = (free(), free());
    let bin = env!("CARGO_BIN_EXE_bodyschema");
    let out = Command::new(bin)
        .args(["serve", "--exact", "--no-multicast", "--web", "0"])
        .args(["--web-allow-origin", "robot.example"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--web-allow-origin 'robot.example'"), "{err}");

    let mut child = Command::new(bin)
        .args(["serve", "--exact", "--no-multicast"])
        .arg(format!("--listen=tcp/127.0.0.1:{zport}"))
        .args(["--web", &wport.to_string()])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let addr = loop {
        let line = lines
            .next()
            .expect("serve ended before naming its web address")
            .unwrap();
        if let Some(a) = line.strip_prefix("web: http://") {
            break a.trim_end_matches('/').to_string();
        }
    };
    assert_eq!(addr, format!("127.0.0.1:{wport}"));
    let addr: SocketAddr = addr.parse().unwrap();
    let evil = format!("http://{}.example", "e".repeat(5000));
    assert_eq!(open_ws(addr, &[("Origin", &evil)]).err(), Some(403));
    assert!(open_ws(addr, &[("Origin", &format!("http://{addr}"))]).is_ok());
    let ok = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    let rest: Vec<String> = lines.map_while(|l| l.ok()).collect();
    let status = child.wait().unwrap();
    assert!(
        status.success(),
        "serve ended {status} after SIGINT: {rest:?}"
    );
    let refused = rest
        .iter()
        .find(|l| l.contains("403"))
        .unwrap_or_else(|| panic!("no refusal logged: {rest:?}"));
    assert!(refused.len() < 400, "{refused}");
    assert!(refused.contains("bytes in all"), "{refused}");
}
