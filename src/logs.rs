//! Logging what network peers cause, so that a flood of bad messages cannot fill a disk: a
//! [`Throttle`] lets a few lines a second through per cause and counts the rest, and [`clip`]
//! cuts a peer's text to [`PEER_ECHO_BYTES`] before it goes into a line. The ROS 2 node, the
//! service and the web server log through them.

use std::borrow::Cow;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Most bytes of a peer's text one log line or stored error echoes.
pub const PEER_ECHO_BYTES: usize = 200;

/// Lines per second per cause that [`Throttle::default`] lets through.
pub const LINES_PER_S: u32 = 5;

/// Most causes a throttle tells apart; further ones share one budget, so that a peer cannot
/// grow the table by inventing causes.
const MAX_CAUSES: usize = 256;
const OTHER: &str = "(other causes)";
const WINDOW: Duration = Duration::from_secs(1);

/// `text` (a peer's) as it may appear in a log line: control characters escaped, so that it
/// cannot forge lines, and cut after [`PEER_ECHO_BYTES`] bytes with the size of the whole said.
pub fn clip(text: &str) -> Cow<'_, str> {
    clip_to(text, PEER_ECHO_BYTES)
}

/// [`clip`] to `max` bytes: [`PEER_ECHO_BYTES`] for a peer's text, more to bound a whole
/// message whose quotes of it are clipped already.
pub fn clip_to(text: &str, max: usize) -> Cow<'_, str> {
    if text.len() <= max && !text.chars().any(char::is_control) {
        return Cow::Borrowed(text);
    }
    let mut out = String::with_capacity(max.min(text.len()) + 32);
    let mut cut = false;
    for c in text.chars() {
        let before = out.len();
        if c.is_control() {
            let _ = write!(out, "{}", c.escape_default());
        } else {
            out.push(c);
        }
        if out.len() > max {
            out.truncate(before);
            cut = true;
            break;
        }
    }
    if cut {
        let _ = write!(out, "… ({} bytes in all)", text.len());
    }
    Cow::Owned(out)
}

#[derive(Debug)]
struct Window {
    start: Instant,
    written: u32,
    held: u64,
}

/// Lets at most `lines_per_s` lines a second through for each cause and counts the ones it
/// holds back; the next line of that cause let through, or [`Throttle::flush`] once its second
/// is over, says how many were held. Shared by threads (`&self`).
#[derive(Debug)]
pub struct Throttle {
    per_s: u32,
    causes: Mutex<HashMap<String, Window>>,
}

impl Default for Throttle {
    fn default() -> Throttle {
        Throttle::new(LINES_PER_S)
    }
}

impl Throttle {
    /// A throttle of `lines_per_s` lines a second per cause (at least 1).
    pub fn new(lines_per_s: u32) -> Throttle {
        Throttle {
            per_s: lines_per_s.max(1),
            causes: Mutex::default(),
        }
    }

    /// The line to write now for `cause` (a fixed text, not a peer's: the topic and field),
    /// or `None` when this cause has had its lines this second (the line is counted). A line let
    /// through after some were held back says how many.
    pub fn admit(&self, cause: &str, now: Instant, line: &str) -> Option<String> {
        let mut causes = self.causes.lock().unwrap_or_else(|p| p.into_inner());
        let key = if causes.contains_key(cause) {
            cause
        } else {
            if causes.len() >= MAX_CAUSES {
                // Forget the causes that have nothing left to tell.
                causes.retain(|_, w| w.held > 0 || now.duration_since(w.start) < WINDOW);
            }
            if causes.len() >= MAX_CAUSES {
                OTHER
            } else {
                cause
            }
        };
        let w = causes.entry(key.to_string()).or_insert(Window {
            start: now,
            written: 0,
            held: 0,
        });
        if now.duration_since(w.start) >= WINDOW {
            let (held, since) = (w.held, now.duration_since(w.start));
            *w = Window {
                start: now,
                written: 1,
                held: 0,
            };
            return Some(if held > 0 {
                format!(
                    "{line} ({held} more like it in the {:.1} s before, not shown)",
                    since.as_secs_f64()
                )
            } else {
                line.to_string()
            });
        }
        if w.written < self.per_s {
            w.written += 1;
            Some(line.to_string())
        } else {
            w.held += 1;
            None
        }
    }

    /// A line for each cause whose lines were held back in a second that is over by `now`,
    /// saying how many; those causes start afresh.
    pub fn flush(&self, now: Instant) -> Vec<String> {
        self.take(|w| now.duration_since(w.start) >= WINDOW)
    }

    /// A line for every cause with lines held back, whether or not its second is over (at the
    /// end of a run).
    pub fn drain(&self) -> Vec<String> {
        self.take(|_| true)
    }

    fn take(&self, due: impl Fn(&Window) -> bool) -> Vec<String> {
        let mut causes = self.causes.lock().unwrap_or_else(|p| p.into_inner());
        let mut out = Vec::new();
        causes.retain(|cause, w| {
            if !due(w) {
                return true;
            }
            if w.held > 0 {
                out.push(format!(
                    "{cause}: {} more lines like the last, not shown (at most {} a second)",
                    w.held, self.per_s
                ));
            }
            false
        });
        out.sort();
        out
    }
}
