//! Plain HTTP: accepting connections within the caps, reading and judging a request's head,
//! answering it whole and lingering before the socket is closed.

#[allow(unused_imports)]
use super::*;

pub(super) fn accept(listener: TcpListener, shared: Arc<Shared>) {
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
pub(super) const REFUSING: usize = 256;

/// Answers each connection past the cap 503 and lingers on it (see [`linger`]) for up to a
/// second, all on one thread and without blocking on any: a flood costs one thread.
pub(super) fn refuse_busy(incoming: mpsc::Receiver<TcpStream>) {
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
pub(super) struct Head {
    pub(super) method: String,
    pub(super) path: String,
    pub(super) host: Option<String>,
    pub(super) origin: Option<String>,
    pub(super) upgrade: bool,
    pub(super) ws_key: Option<String>,
    pub(super) ws_version: Option<String>,
    pub(super) body: bool,
    /// Bytes of the head; what follows in the buffer is the client's next bytes.
    pub(super) len: usize,
}

pub(super) enum HeadRead {
    Head(Head),
    /// An answer to give instead (a malformed, oversized or late head).
    Refuse(&'static str, &'static str),
    /// The client left, or the server stops.
    Gone,
}

/// Reads until the head is complete, the client leaves, the head is refused or its time is up.
pub(super) fn read_head(stream: &mut TcpStream, buf: &mut Vec<u8>, sh: &Shared) -> HeadRead {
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

pub(super) fn is_timeout(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    )
}

/// The head at the start of `buf`: `Ok(None)` while incomplete, `Err` when malformed.
pub(super) fn parse_head(buf: &[u8]) -> std::result::Result<Option<Head>, ()> {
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
pub(super) fn serve(mut stream: TcpStream, peer: SocketAddr, slot: RequestSlot) {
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
        let why = forbidden(
            &sh,
            peer,
            ("Host", host),
            "is not this server",
            "is not this \
             server's address (serve --web-allow-host names others)",
        );
        return refuse(&mut stream, "403 Forbidden", &why);
    }
    if let Some(origin) = head.origin.as_deref()
        && !sh.gate.origin_ok(origin, host)
    {
        let why = forbidden(
            &sh,
            peer,
            ("Origin", origin),
            "is another site",
            "is not this \
             server (serve --web-allow-origin allows others)",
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

/// A request refused with 403 for the `Host` or `Origin` it names (`named`: the header and its
/// value), counted and logged (`logged`: why, in the log); the reply's text (`why`: why, and who
/// may be allowed).
fn forbidden(
    sh: &Shared,
    peer: SocketAddr,
    (header, value): (&str, &str),
    logged: &str,
    why: &str,
) -> String {
    sh.forbidden.fetch_add(1, Ordering::Relaxed);
    let value = clip(value);
    let cause = format!("forbidden {}", header.to_ascii_lowercase());
    sh.log(&cause, || {
        format!("web: refused {peer} with 403: {header} '{value}' {logged}")
    });
    format!("{header} '{value}' {why}\n")
}

/// A response to write.
pub(super) struct Reply<'a> {
    pub(super) status: &'a str,
    pub(super) kind: &'a str,
    pub(super) body: &'a [u8],
    /// Headers beside the usual ones, each ending in CRLF.
    pub(super) extra: &'a str,
    /// For a HEAD: the head alone.
    pub(super) head_only: bool,
}

impl<'a> Reply<'a> {
    pub(super) fn text(status: &'a str, body: &'a str) -> Reply<'a> {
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
pub(super) fn answer(stream: &mut TcpStream, sh: &Shared, r: Reply) {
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
pub(super) fn write_by(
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
pub(super) fn linger(stream: &mut TcpStream) {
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
