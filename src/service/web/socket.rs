//! A page's WebSocket: the upgrade, then its queued messages out and its pongs in.

#[allow(unused_imports)]
use super::*;

/// Upgrades the connection to a page's WebSocket, taking a page slot, and streams to it.
pub(super) fn websocket(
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
pub(super) fn stream_to(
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
