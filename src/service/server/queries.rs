//! A query's way through the service: its place among those in flight, the light or the heavy
//! lane, parsing, answering under its deadline, and the error replies.

#[allow(unused_imports)]
use super::*;

/// Holds one query's place in `in_flight` until dropped, on whichever lane it ends.
pub(super) struct InFlight(pub(super) Arc<Shared>);

impl Drop for InFlight {
    fn drop(&mut self) {
        self.0.in_flight.fetch_sub(1, Ordering::SeqCst);
    }
}

pub(super) fn dispatch(sh: &Arc<Shared>, kind: Kind, query: Query) {
    if sh.stopping.load(Ordering::SeqCst) {
        return cancel(sh, kind, &query);
    }
    let deadline = Instant::now() + sh.deadline;
    if sh.in_flight.fetch_add(1, Ordering::SeqCst) >= sh.max_in_flight {
        sh.in_flight.fetch_sub(1, Ordering::SeqCst);
        sh.busy.fetch_add(1, Ordering::Relaxed);
        let why = format!(
            "busy: {} queries are already waiting; try again",
            sh.max_in_flight
        );
        return reply_error(
            &query,
            ErrorReply {
                request: kind.name().into(),
                field: "request".into(),
                message: why,
                cancelled: false,
                busy: true,
            },
        );
    }
    let slot = InFlight(sh.clone());
    rayon::spawn(move || light_lane(slot, kind, query, deadline));
}

/// Parses a query and answers it here, or hands it to the heavy lane when its work may be long.
pub(super) fn light_lane(slot: InFlight, kind: Kind, query: Query, deadline: Instant) {
    let sh = slot.0.clone();
    // A request that can be refused without work is refused even when late: the field at
    // fault says more than a deadline.
    let admitted = guarded(&sh, kind, &query, || {
        if sh.stopping.load(Ordering::SeqCst) {
            cancel(&sh, kind, &query);
            return None;
        }
        let admitted =
            parse_request(&sh, kind, &query).and_then(|r| r.work(&sh.engine).map(|work| (r, work)));
        match admitted {
            Err(e) => {
                refuse(&sh, kind, &query, e);
                None
            }
            Ok(_) if Instant::now() >= deadline => {
                cut_off(
                    &sh,
                    kind,
                    &query,
                    "it waited past its deadline before it could run",
                );
                None
            }
            Ok(a) => Some(a),
        }
    });
    let Some((request, work)) = admitted.flatten() else {
        return;
    };
    if work > sh.heavy_steps {
        sh.heavy.fetch_add(1, Ordering::Relaxed);
        let heavy = sh.clone();
        heavy.heavy_lane.spawn(move || {
            let sh = slot.0.clone();
            guarded(&sh, kind, &query, || {
                answer(&sh, kind, &query, request, deadline)
            });
        });
    } else {
        guarded(&sh, kind, &query, || {
            answer(&sh, kind, &query, request, deadline)
        });
    }
}

/// Runs `f`; a panic becomes an "internal error" reply and is counted.
pub(super) fn guarded<T>(
    sh: &Shared,
    kind: Kind,
    query: &Query,
    f: impl FnOnce() -> T,
) -> Option<T> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(v) => Some(v),
        Err(_) => {
            sh.panics.fetch_add(1, Ordering::Relaxed);
            let why = "internal error while answering (reported as a bug)";
            reply_failure(query, kind, "request", why.into(), false);
            None
        }
    }
}

pub(super) fn cancel(sh: &Shared, kind: Kind, query: &Query) {
    sh.cancelled.fetch_add(1, Ordering::Relaxed);
    let why = "cancelled: the service is shutting down";
    reply_failure(query, kind, "request", why.into(), true);
}

pub(super) fn cut_off(sh: &Shared, kind: Kind, query: &Query, why: &str) {
    sh.cut.fetch_add(1, Ordering::Relaxed);
    let message = format!("cut off after {} ms: {why}", sh.deadline.as_millis());
    reply_failure(query, kind, "deadline", message, false);
}

pub(super) fn refuse(sh: &Shared, kind: Kind, query: &Query, e: FieldError) {
    sh.rejected.fetch_add(1, Ordering::Relaxed);
    reply_failure(query, kind, &e.field, e.message, false);
}

/// An error reply for a query of `kind`, naming `field`.
pub(super) fn reply_failure(
    query: &Query,
    kind: Kind,
    field: &str,
    message: String,
    cancelled: bool,
) {
    reply_error(
        query,
        ErrorReply {
            request: kind.name().into(),
            field: field.into(),
            message,
            cancelled,
            busy: false,
        },
    );
}

pub(super) fn reply_error(query: &Query, e: ErrorReply) {
    let json = serde_json::to_vec(&e).expect("an error reply serialises");
    let _ = query
        .reply_err(json)
        .encoding(Encoding::APPLICATION_JSON)
        .wait();
}

/// A parsed query.
pub(super) enum Request {
    Reach(ReachRequest),
    Imagine(ImagineRequest),
    Fk(FkRequest),
    Info,
    Schema,
    NextLooks(NextLooksRequest),
    PredictedError(PredictedErrorRequest),
    Versions,
    Rollback(RollbackRequest),
}

/// Relaxation steps a chosen look is counted as when sorting queries into lanes: choosing one
/// (about 10 ms) weighs like a reach with its restarts, so a batch runs on the heavy lane.
const STEPS_PER_CHOSEN_LOOK: usize = 500;

impl Request {
    /// Most relaxation steps answering it may take; refused if it asks for more than one
    /// reply may carry.
    pub(super) fn work(&self, engine: &Engine) -> std::result::Result<usize, FieldError> {
        match self {
            Request::Reach(r) => engine.reach_work(r),
            Request::Imagine(r) => Ok(engine.imagine_work(r)),
            Request::NextLooks(r) => {
                Ok(r.count.unwrap_or(1).min(MAX_NEXT_LOOKS) * STEPS_PER_CHOSEN_LOOK)
            }
            Request::Fk(_)
            | Request::Info
            | Request::Schema
            | Request::PredictedError(_)
            | Request::Versions => Ok(0),
            // Rebuilding the bodies weighs like a reach with restarts.
            Request::Rollback(_) => Ok(STEPS_PER_CHOSEN_LOOK),
        }
    }
}

pub(super) fn parse_request(
    sh: &Shared,
    kind: Kind,
    query: &Query,
) -> std::result::Result<Request, FieldError> {
    let empty = zenoh::bytes::ZBytes::default();
    let payload = query.payload().unwrap_or(&empty);
    check_size(payload.len())?;
    let bytes = payload.to_bytes();
    let no_body = |what: &str| {
        let text = std::str::from_utf8(&bytes).unwrap_or("?").trim();
        if text.is_empty() || text == "{}" {
            Ok(())
        } else {
            Err(FieldError::new(
                "request",
                format!("{what} takes no request body"),
            ))
        }
    };
    Ok(match kind {
        Kind::Reach => {
            let r: ReachRequest = parse(&bytes)?;
            check_motion_id(&r)?;
            if sh.trusted && r.execute == Some(true) {
                return Err(FieldError::new(
                    "execute",
                    format!(
                        "this service executes motions only through {}/execute, which only the \
                         robot's writers may ask",
                        sh.prefix
                    ),
                ));
            }
            Request::Reach(r)
        }
        Kind::Execute => {
            let mut r: ReachRequest = parse(&bytes)?;
            if r.execute == Some(false) {
                return Err(FieldError::new(
                    "execute",
                    "execute: false on the execute key; ask reach to plan without executing",
                ));
            }
            r.execute = Some(true);
            check_motion_id(&r)?;
            Request::Reach(r)
        }
        Kind::Imagine => Request::Imagine(parse(&bytes)?),
        Kind::Fk => Request::Fk(parse(&bytes)?),
        Kind::NextLooks => Request::NextLooks(parse(&bytes)?),
        Kind::PredictedError => Request::PredictedError(parse(&bytes)?),
        Kind::Info => {
            no_body("info")?;
            Request::Info
        }
        Kind::Schema => {
            no_body("schema")?;
            Request::Schema
        }
        Kind::Versions => {
            no_body("versions")?;
            Request::Versions
        }
        Kind::Rollback => Request::Rollback(parse(&bytes)?),
    })
}

pub(super) fn answer(sh: &Shared, kind: Kind, query: &Query, request: Request, deadline: Instant) {
    if sh.stopping.load(Ordering::SeqCst) {
        return cancel(sh, kind, query);
    }
    if Instant::now() >= deadline {
        return cut_off(
            sh,
            kind,
            query,
            "it waited past its deadline before it could run",
        );
    }
    match run_request(sh, request, deadline) {
        Ok(json) if json.len() > sh.max_reply_bytes => {
            sh.too_large.fetch_add(1, Ordering::Relaxed);
            let why = format!(
                "the reply would be {} bytes, more than the {} this service sends (ask for a \
                 shorter tau_s, or execute without trajectory: true)",
                json.len(),
                sh.max_reply_bytes
            );
            reply_failure(query, kind, "reply", why, false);
        }
        Ok(json) => {
            sh.answered.fetch_add(1, Ordering::Relaxed);
            // On the key asked: the shared one, or this instance's own.
            let key = query.key_expr().clone();
            let _ = query
                .reply(key, json)
                .encoding(Encoding::APPLICATION_JSON)
                .wait();
        }
        Err(e) if e.field == "deadline" => cut_off(
            sh,
            kind,
            query,
            "its work ran past the deadline and was stopped",
        ),
        Err(e) => refuse(sh, kind, query, e),
    }
}

pub(super) fn run_request(
    sh: &Shared,
    request: Request,
    deadline: Instant,
) -> std::result::Result<Vec<u8>, FieldError> {
    match request {
        Request::Reach(req) if req.id.is_some() => {
            let id = req.id.clone().expect("an id");
            // Taken before the motion runs, so that a repeat arriving meanwhile is refused.
            match sh.executed.begin(&id)? {
                Some(first) => Ok(first),
                None => {
                    let answer = run_request(
                        sh,
                        Request::Reach(ReachRequest { id: None, ..req }),
                        deadline,
                    );
                    sh.executed.end(&id, answer.as_ref().ok());
                    answer
                }
            }
        }
        Request::Reach(req) => {
            let out = sh.engine.reach(&req, Some(deadline))?;
            let mut reply = out.reply;
            if req.execute == Some(true)
                && let Some(traj) = out.motion
            {
                let id = sh.motions.fetch_add(1, Ordering::SeqCst) + 1;
                reply.motion = Some(id);
                let _ = sh
                    .stream
                    .lock()
                    .expect("stream lock")
                    .send(Motion { id, traj });
            }
            Ok(json(&reply))
        }
        Request::Imagine(req) => Ok(json(&sh.engine.imagine(&req, Some(deadline))?)),
        Request::Fk(req) => Ok(json(&sh.engine.fk(&req)?)),
        Request::NextLooks(req) => Ok(json(&sh.engine.next_looks(&req)?)),
        Request::PredictedError(req) => Ok(json(&sh.engine.predicted_error(&req)?)),
        Request::Info => {
            let mut info = sh.engine.info(&sh.prefix);
            info.queries = Some(sh.stats());
            info.instance = Some(sh.instance.clone());
            Ok(json(&info))
        }
        Request::Versions => Ok(json(&sh.engine.versions_reply()?)),
        Request::Rollback(req) => Ok(json(&sh.engine.rollback(&req)?)),
        Request::Schema => {
            let mut reply = sh.engine.schema_reply();
            if reply.version.is_some() {
                reply.leader = Some(sh.peers.leader(&sh.instance));
            }
            reply.dropped = sh.inbox.dropped.load(Ordering::Relaxed);
            Ok(json(&reply))
        }
    }
}

pub(super) fn json<T: serde::Serialize>(v: &T) -> Vec<u8> {
    serde_json::to_vec(v).expect("a reply serialises")
}

/// A motion's id names an executed motion: 1 to 128 bytes, with `execute` only.
fn check_motion_id(r: &ReachRequest) -> std::result::Result<(), FieldError> {
    let Some(id) = &r.id else {
        return Ok(());
    };
    if r.execute != Some(true) {
        return Err(FieldError::new(
            "id",
            "an id names an executed motion: give it with execute (or on .../execute)",
        ));
    }
    if id.is_empty() || id.len() > MAX_OBSERVATION_ID {
        return Err(FieldError::new(
            "id",
            format!("{} bytes: give 1 to {MAX_OBSERVATION_ID}", id.len()),
        ));
    }
    Ok(())
}

/// Each id's answer (`None` while it runs), and the ids oldest first.
type Answers = (
    std::collections::HashMap<String, Option<Vec<u8>>>,
    VecDeque<String>,
);

/// The motions this instance executed by id, with their answers (the last [`EXECUTED`]).
#[derive(Default)]
pub(super) struct Executed {
    answers: Mutex<Answers>,
}

/// How many executed motions' ids an instance remembers.
pub const EXECUTED: usize = 4096;

impl Executed {
    /// The first answer to `id` if it ran; else `id` is marked running (`None`). A repeat while
    /// it runs is refused.
    fn begin(&self, id: &str) -> std::result::Result<Option<Vec<u8>>, FieldError> {
        let mut a = self.answers.lock().expect("executed lock");
        match a.0.get(id) {
            Some(Some(first)) => return Ok(Some(first.clone())),
            Some(None) => {
                return Err(FieldError::new(
                    "id",
                    format!("motion '{id}' is being planned; its answer comes to the first ask"),
                ));
            }
            None => {}
        }
        if a.1.len() == EXECUTED
            && let Some(old) = a.1.pop_front()
        {
            a.0.remove(&old);
        }
        a.0.insert(id.to_string(), None);
        a.1.push_back(id.to_string());
        Ok(None)
    }

    /// `id` ended: its answer kept, or (refused, it moved nothing) forgotten.
    fn end(&self, id: &str, answer: Option<&Vec<u8>>) {
        let mut a = self.answers.lock().expect("executed lock");
        match answer {
            Some(json) => {
                a.0.insert(id.to_string(), Some(json.clone()));
            }
            None => {
                a.0.remove(id);
                a.1.retain(|x| x != id);
            }
        }
    }
}
