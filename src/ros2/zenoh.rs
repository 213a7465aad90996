//! The node on rmw_zenoh (`bodyschema ros2 --rmw zenoh`): the same topics and answers as on
//! DDS, in rmw_zenoh's conventions, so that a ROS 2 system running rmw_zenoh (Tier 1 since
//! Kilted) reaches it. It takes `/joint_states`, `/bodyschema/goal` and `/bodyschema/pose_goal`
//! and publishes `/bodyschema/joint_trajectory` and `/bodyschema/goal_result`; the
//! FollowJointTrajectory action, `/compute_ik`, `/tf`, `/bodyschema/cancel` and
//! `/robot_description` are DDS only.
//!
//! The conventions, from rmw_zenoh's design doc and source (`rmw_zenoh_cpp/src/detail`:
//! `liveliness_utils.cpp`, `rmw_publisher_data.cpp`, `attachment_helpers.cpp`):
//! - A topic's key expression is `<domain>/<topic without its leading '/'>/<DDS type
//!   name>/<RIHS01 type hash>` (`0/bodyschema/goal/geometry_msgs::msg::dds_::PointStamped_/
//!   RIHS01_4c02...`), the hash from [`super::type_hash`].
//! - Each entity declares a liveliness token `@ros2_lv/<domain>/<session id>/<node id>/<entity
//!   id>/<NN|MP|MS>/<enclave>/<namespace>/<node>[/<topic>/<type>/<hash>/<QoS>]`, every '/' in a
//!   name written '%'; the QoS field leaves out what equals rmw_zenoh's default (reliable,
//!   volatile, keep last 42, no deadline, lifespan or lease), so ROS 2's default QoS (keep last
//!   10) is `::,10:,:,:,,`.
//! - Payloads are CDR with their 4-byte encapsulation header, as on DDS.
//! - Each sample carries an attachment in Zenoh's serialization: the publisher's sequence number
//!   (i64, from 1), the source time (i64 ns since the epoch) and its 16-byte GID (a length
//!   byte 16, then the bytes). A GID is the XXH3-128 of the entity's liveliness key, its low
//!   64 bits then its high 64, each little-endian, as rmw_zenoh derives it; a GID names the
//!   publisher in a subscriber's message info.
//!
//! rmw_zenoh vendors zenoh-c 1.x; the zenoh crate here is 1.10, the same protocol.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use serde::Serialize;
use serde::de::DeserializeOwned;
use zenoh::Wait;

use super::msg::{JointState, JointTrajectory, PointStamped, PoseStamped};
use super::result::{self, GoalResult, Outlet, RESULT_TOPIC, TRAJECTORY_TOPIC};
use super::{Log, NodeConfig, NodeCounts, Planner, clip, type_hash};
use crate::body::Body;
use crate::error::{Error, Result};
use crate::logs::Throttle;
use crate::zenoh_config::zerr;

/// rmw_zenoh's liveliness admin space.
pub const ADMIN_SPACE: &str = "@ros2_lv";
/// The QoS field of a liveliness token for ROS 2's default QoS, which every topic of the node
/// uses: only the depth, 10, differs from rmw_zenoh's default (42).
pub const DEFAULT_QOS: &str = "::,10:,:,:,,";
/// rmw_zenoh's session default: a Zenoh router on this machine.
pub const DEFAULT_CONNECT: &str = "tcp/localhost:7447";
/// CDR, little-endian: the encapsulation header of every payload the node sends.
const CDR_LE: [u8; 4] = [0, 1, 0, 0];
/// The largest payload the node decodes (a JointState of many thousand joints fits).
pub const MAX_PAYLOAD_BYTES: usize = 4 << 20;

/// A graph entity's kind in its liveliness token.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Entity {
    /// A node (`NN`).
    Node,
    /// A publisher (`MP`).
    Publisher,
    /// A subscription (`MS`).
    Subscription,
}

impl Entity {
    fn code(self) -> &'static str {
        match self {
            Entity::Node => "NN",
            Entity::Publisher => "MP",
            Entity::Subscription => "MS",
        }
    }
}

/// `pkg/msg/Name` as DDS (and rmw_zenoh) names it: `pkg::msg::dds_::Name_`.
pub fn dds_type_name(ros_type: &str) -> String {
    let mut parts = ros_type.rsplitn(2, '/');
    let name = parts.next().unwrap_or_default();
    let rest = parts.next().unwrap_or_default().replace('/', "::");
    format!("{rest}::dds_::{name}_")
}

fn hash_of(ros_type: &str) -> Result<String> {
    type_hash::type_hash(ros_type).ok_or_else(|| {
        Error::Invalid(format!(
            "rmw_zenoh: no type description for {ros_type} (the node's zenoh transport speaks \
             only its own topics' types)"
        ))
    })
}

/// The key expression of `topic` (`/bodyschema/goal`) of type `ros_type`
/// (`geometry_msgs/msg/PointStamped`) on `domain`.
pub fn topic_key(domain: u16, topic: &str, ros_type: &str) -> Result<String> {
    Ok(format!(
        "{domain}/{}/{}/{}",
        topic.trim_matches('/'),
        dds_type_name(ros_type),
        hash_of(ros_type)?
    ))
}

/// The liveliness key expression of an entity of node `/<node>` (root namespace, root enclave)
/// in session `zid`: `topic` and its type for a publisher or a subscription.
pub fn liveliness_key(
    domain: u16,
    zid: &str,
    node_id: u64,
    entity_id: u64,
    kind: Entity,
    node: &str,
    topic: Option<(&str, &str)>,
) -> Result<String> {
    let mangle = |s: &str| s.replace('/', "%");
    let mut k = format!(
        "{ADMIN_SPACE}/{domain}/{zid}/{node_id}/{entity_id}/{}/%/%/{}",
        kind.code(),
        mangle(node)
    );
    if let Some((topic, ros_type)) = topic {
        k.push_str(&format!(
            "/{}/{}/{}/{DEFAULT_QOS}",
            mangle(topic),
            dds_type_name(ros_type),
            hash_of(ros_type)?
        ));
    }
    Ok(k)
}

/// An entity's GID as rmw_zenoh derives it: the XXH3-128 of its liveliness key expression, low
/// 64 bits first, little-endian.
pub fn gid_of(liveliness_key: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(liveliness_key.as_bytes()).to_le_bytes()
}

/// A sample's attachment: sequence number, source time (ns since the epoch), source GID.
pub fn attachment(sequence: i64, time_ns: i64, gid: &[u8; 16]) -> Vec<u8> {
    let mut a = Vec::with_capacity(33);
    a.extend_from_slice(&sequence.to_le_bytes());
    a.extend_from_slice(&time_ns.to_le_bytes());
    // Zenoh's serialization writes a sequence's length (LEB128, 16 fits one byte) first.
    a.push(16);
    a.extend_from_slice(gid);
    a
}

/// An attachment's sequence number, source time and GID; `None` when it is not one.
pub fn parse_attachment(a: &[u8]) -> Option<(i64, i64, [u8; 16])> {
    if a.len() != 33 || a[16] != 16 {
        return None;
    }
    let sequence = i64::from_le_bytes(a[0..8].try_into().ok()?);
    let time_ns = i64::from_le_bytes(a[8..16].try_into().ok()?);
    Some((sequence, time_ns, a[17..33].try_into().ok()?))
}

/// A message as CDR with its encapsulation header (little-endian).
pub fn encode<M: Serialize>(m: &M) -> Result<Vec<u8>> {
    let body = cdr_encoding::to_vec::<M, byteorder::LittleEndian>(m)
        .map_err(|e| Error::Invalid(format!("CDR encoding: {e}")))?;
    let mut out = Vec::with_capacity(body.len() + 4);
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&body);
    Ok(out)
}

/// A message from CDR with its encapsulation header (either byte order); the error says why
/// it is not one.
pub fn decode<M: DeserializeOwned>(b: &[u8]) -> std::result::Result<M, String> {
    if b.len() > MAX_PAYLOAD_BYTES {
        return Err(format!(
            "{} bytes: the node decodes at most {MAX_PAYLOAD_BYTES}",
            b.len()
        ));
    }
    let (Some(h), Some(body)) = (b.get(..4), b.get(4..)) else {
        return Err(format!(
            "{} bytes: no CDR encapsulation header (4 bytes)",
            b.len()
        ));
    };
    let r = match (h[0], h[1]) {
        (0, 1) => cdr_encoding::from_bytes::<M, byteorder::LittleEndian>(body),
        (0, 0) => cdr_encoding::from_bytes::<M, byteorder::BigEndian>(body),
        _ => {
            return Err(format!(
                "encapsulation {:02x}{:02x}: not plain CDR",
                h[0], h[1]
            ));
        }
    };
    r.map(|(m, _)| m).map_err(|e| format!("CDR: {e}"))
}

/// A publisher in rmw_zenoh's manner: its key, its token and the attachment it stamps.
struct ZPublisher {
    publisher: zenoh::pubsub::Publisher<'static>,
    _token: zenoh::liveliness::LivelinessToken,
    gid: [u8; 16],
    sequence: i64,
}

impl ZPublisher {
    fn put(&mut self, payload: Vec<u8>) -> std::result::Result<(), String> {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i64);
        let a = attachment(self.sequence, now, &self.gid);
        self.sequence += 1;
        self.publisher
            .put(payload)
            .attachment(a)
            .wait()
            .map_err(|e| e.to_string())
    }
}

struct ZenohOutlet {
    trajectories: ZPublisher,
    results: ZPublisher,
}

impl Outlet for ZenohOutlet {
    fn trajectory(&mut self, t: &JointTrajectory) -> std::result::Result<(), String> {
        let b = encode(t).map_err(|e| e.to_string())?;
        self.trajectories.put(b)
    }

    fn result(&mut self, r: &GoalResult) -> std::result::Result<(), String> {
        let b = encode(r).map_err(|e| e.to_string())?;
        self.results.put(b)
    }
}

/// The topics the node takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Input {
    JointStates,
    Goal,
    PoseGoal,
}

const INPUTS: [(Input, &str, &str); 3] = [
    (
        Input::JointStates,
        "/joint_states",
        "sensor_msgs/msg/JointState",
    ),
    (
        Input::Goal,
        "/bodyschema/goal",
        "geometry_msgs/msg/PointStamped",
    ),
    (
        Input::PoseGoal,
        "/bodyschema/pose_goal",
        "geometry_msgs/msg/PoseStamped",
    ),
];

/// Samples waiting for the node's loop; beyond this a flood's samples are dropped and counted.
const QUEUE: usize = 1024;

/// A sample's payload, or the size of one too large to take.
type Sample = std::result::Result<Vec<u8>, usize>;

/// The node's Zenoh session and graph entities: ids for tokens, as rmw_zenoh numbers them.
struct Graph {
    session: zenoh::Session,
    zid: String,
    domain: u16,
    node: String,
    next_id: u64,
    tokens: Vec<zenoh::liveliness::LivelinessToken>,
}

impl Graph {
    fn token(
        &mut self,
        kind: Entity,
        topic: Option<(&str, &str)>,
    ) -> Result<(String, zenoh::liveliness::LivelinessToken)> {
        let id = self.next_id;
        self.next_id += 1;
        let k = liveliness_key(self.domain, &self.zid, 0, id, kind, &self.node, topic)?;
        let t = self
            .session
            .liveliness()
            .declare_token(k.clone())
            .wait()
            .map_err(zerr("liveliness token"))?;
        Ok((k, t))
    }

    fn publisher(&mut self, topic: &str, ros_type: &str) -> Result<ZPublisher> {
        let key = topic_key(self.domain, topic, ros_type)?;
        let publisher = self
            .session
            .declare_publisher(key)
            .wait()
            .map_err(zerr("publisher"))?;
        let (k, token) = self.token(Entity::Publisher, Some((topic, ros_type)))?;
        Ok(ZPublisher {
            publisher,
            _token: token,
            gid: gid_of(&k),
            sequence: 1,
        })
    }

    fn subscribe(
        &mut self,
        input: Input,
        topic: &str,
        ros_type: &str,
        tx: mpsc::SyncSender<(Input, Sample)>,
        overflow: Arc<AtomicU64>,
    ) -> Result<zenoh::pubsub::Subscriber<()>> {
        let key = topic_key(self.domain, topic, ros_type)?;
        let sub = self
            .session
            .declare_subscriber(key)
            .callback(move |s| {
                let p = s.payload();
                // An oversized sample is passed on by its size alone, for the loop to refuse.
                let bytes = if p.len() > MAX_PAYLOAD_BYTES {
                    Err(p.len())
                } else {
                    Ok(p.to_bytes().into_owned())
                };
                if tx.try_send((input, bytes)).is_err() {
                    overflow.fetch_add(1, Ordering::Relaxed);
                }
            })
            .wait()
            .map_err(zerr("subscriber"))?;
        let (_, t) = self.token(Entity::Subscription, Some((topic, ros_type)))?;
        self.tokens.push(t);
        Ok(sub)
    }
}

/// Runs the node on rmw_zenoh, in the session `session_config` configures, until `stop` is set
/// (checked every 100 ms); `log` as [`super::run`]'s.
pub fn run(
    body: &Body,
    cfg: &NodeConfig,
    session_config: zenoh::Config,
    stop: &AtomicBool,
    log: &mut dyn FnMut(&str),
) -> Result<NodeCounts> {
    cfg.check_domain()?;
    body.check_motion_rate(cfg.rate_hz)?;
    let mut planner = Planner::new(body, &cfg.frame, cfg.rate_hz);
    let session = zenoh::open(session_config)
        .wait()
        .map_err(zerr("session"))?;
    let mut graph = Graph {
        zid: session.zid().to_string(),
        session,
        domain: cfg.domain_id,
        node: cfg.name.clone(),
        next_id: 0,
        tokens: Vec::new(),
    };
    let (_, node_token) = graph.token(Entity::Node, None)?;
    graph.tokens.push(node_token);
    let out = ZenohOutlet {
        trajectories: graph.publisher(TRAJECTORY_TOPIC, "trajectory_msgs/msg/JointTrajectory")?,
        results: graph.publisher(RESULT_TOPIC, "bodyschema_msgs/msg/GoalResult")?,
    };
    let mut answers = result::Answers::topics_only(cfg, Box::new(out));
    let (tx, rx) = mpsc::sync_channel(QUEUE);
    let overflow = Arc::new(AtomicU64::new(0));
    let mut subs = Vec::new();
    for (input, topic, ros_type) in INPUTS {
        subs.push(graph.subscribe(input, topic, ros_type, tx.clone(), overflow.clone())?);
    }
    drop(tx);
    let mut counts = NodeCounts::default();
    let mut log = Log {
        sink: log,
        throttle: Throttle::default(),
    };
    log.say(&format!(
        "ROS 2 node /{} on rmw_zenoh, domain {} (zenoh session {}): {} joints, goals in frame \
         '{}', motions {}",
        cfg.name,
        cfg.domain_id,
        graph.zid,
        body.dof(),
        cfg.frame,
        answers.sink()
    ));
    let mut overflowed = 0;
    while !stop.load(Ordering::SeqCst) {
        let first = match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(m) => Some(m),
            Err(mpsc::RecvTimeoutError::Timeout) => None,
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        };
        for (input, sample) in first
            .into_iter()
            .chain(std::iter::from_fn(|| rx.try_recv().ok()))
        {
            let t0 = Instant::now();
            take(
                input,
                sample,
                &mut planner,
                &mut answers,
                t0,
                &mut counts,
                &mut log,
            );
        }
        let o = overflow.load(Ordering::Relaxed);
        if o > overflowed {
            counts.dropped += o - overflowed;
            let line = format!(
                "dropped {} samples: the node's queue was full",
                o - overflowed
            );
            log.dropped("zenoh", "queue", &line);
            overflowed = o;
        }
        log.tick();
    }
    drop(subs);
    for l in log.throttle.drain() {
        log.say(&l);
    }
    Ok(counts)
}

/// One sample taken at `t0`: decoded, then as on DDS, a joint state taken or a goal answered.
fn take(
    input: Input,
    sample: Sample,
    planner: &mut Planner,
    answers: &mut result::Answers,
    t0: Instant,
    counts: &mut NodeCounts,
    log: &mut Log,
) {
    let topic = INPUTS.iter().find(|i| i.0 == input).map_or("", |i| i.1);
    let undecodable = |e: String, counts: &mut NodeCounts, log: &mut Log| {
        counts.dropped += 1;
        let line = format!(
            "dropped a message on {topic}: cannot decode it ({})",
            clip(&e)
        );
        log.dropped(topic, "decode", &line);
    };
    let bytes = match sample {
        Ok(b) => b,
        Err(n) => {
            let e = format!("{n} bytes: the node decodes at most {MAX_PAYLOAD_BYTES}");
            return undecodable(e, counts, log);
        }
    };
    let bytes = bytes.as_slice();
    match input {
        Input::JointStates => match decode::<JointState>(bytes) {
            Ok(m) => {
                counts.joint_states += 1;
                let taken = planner.joint_state(&m);
                answers.joint_state(&taken);
                if let Err(r) = taken {
                    counts.dropped += 1;
                    log.dropped(topic, &r.field, &format!("dropped {topic}: {r}"));
                }
            }
            Err(e) => undecodable(e, counts, log),
        },
        Input::Goal => match decode::<PointStamped>(bytes) {
            Ok(m) => {
                let t = planner.plan_goal(&m);
                answers.goal(topic, &m.header, t, t0, counts, log);
            }
            Err(e) => undecodable(e, counts, log),
        },
        Input::PoseGoal => match decode::<PoseStamped>(bytes) {
            Ok(m) => {
                let t = planner.plan_pose_goal(&m);
                answers.goal(topic, &m.header, t, t0, counts, log);
            }
            Err(e) => undecodable(e, counts, log),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros2::msg::{Header, Point, Time};

    #[test]
    fn keys_follow_rmw_zenoh() {
        assert_eq!(
            dds_type_name("geometry_msgs/msg/PointStamped"),
            "geometry_msgs::msg::dds_::PointStamped_"
        );
        assert_eq!(
            topic_key(7, "/bodyschema/goal", "geometry_msgs/msg/PointStamped").unwrap(),
            "7/bodyschema/goal/geometry_msgs::msg::dds_::PointStamped_/\
             RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897"
        );
        let k = liveliness_key(
            0,
            "abc1",
            0,
            3,
            Entity::Subscription,
            "bodyschema",
            Some(("/joint_states", "sensor_msgs/msg/JointState")),
        )
        .unwrap();
        assert_eq!(
            k,
            "@ros2_lv/0/abc1/0/3/MS/%/%/bodyschema/%joint_states/\
             sensor_msgs::msg::dds_::JointState_/\
             RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e/::,10:,:,:,,"
        );
        let n = liveliness_key(0, "abc1", 0, 0, Entity::Node, "bodyschema", None).unwrap();
        assert_eq!(n, "@ros2_lv/0/abc1/0/0/NN/%/%/bodyschema");
        assert!(topic_key(0, "/x", "std_msgs/msg/Nothing").is_err());
    }

    #[test]
    fn attachments_and_payloads_round_trip() {
        let gid = gid_of("@ros2_lv/0/abc1/0/3/MP/%/%/n");
        let a = attachment(42, -5, &gid);
        assert_eq!(a.len(), 33);
        assert_eq!(parse_attachment(&a), Some((42, -5, gid)));
        assert_eq!(parse_attachment(&a[..32]), None);
        assert_ne!(gid, gid_of("@ros2_lv/0/abc1/0/4/MP/%/%/n"));
        // xxHash's reference XXH3-128 (python-xxhash 4.1 `xxh3_128_intdigest`, little-endian)
        // for the empty key, a short one, and lengths past 128 and 240 bytes, where the
        // algorithm changes its path.
        let hex = |g: [u8; 16]| g.iter().map(|b| format!("{b:02x}")).collect::<String>();
        assert_eq!(hex(gid_of("")), "7f498d4624c30160d8984701d306aa99");
        assert_eq!(hex(gid), "f66d36cd90c3ac81b79670c2665eadad");
        let long = "@ros2_lv/0/2e9b34f1c0b5a86f0e0f6b1a7b3c8d90/0/11/MP/%/%/bodyschema/\
                    %bodyschema%joint_trajectory/trajectory_msgs::msg::dds_::JointTrajectory_/\
                    RIHS01_d63e3b8fa4f0e5a1c2b3d4e5f60718293a4b5c6d7e8f90a1b2c3d4e5f6071829/\
                    ::,10:,:,:,,";
        assert_eq!(long.len(), 225);
        assert_eq!(hex(gid_of(long)), "6ba6c0351a27dd181b4a87e0feeeb507");
        assert_eq!(
            hex(gid_of(&"x".repeat(241))),
            "1d6a1a305c9eda140ff3ed131b2f6c58"
        );
        let m = PointStamped {
            header: Header {
                stamp: Time::ZERO,
                frame_id: "root_link".into(),
            },
            point: Point {
                x: 0.25,
                y: -1.0,
                z: 3.5,
            },
        };
        let b = encode(&m).unwrap();
        assert_eq!(&b[..4], &CDR_LE);
        // stamp (8), frame_id (4 + 10, padded to 8), then three doubles.
        assert_eq!(b.len(), 4 + 8 + 16 + 24);
        assert_eq!(decode::<PointStamped>(&b).unwrap(), m);
        assert!(
            decode::<PointStamped>(&b[..3])
                .unwrap_err()
                .contains("header")
        );
        assert!(decode::<PointStamped>(&b[..20]).is_err());
        let mut odd = b.clone();
        odd[1] = 3;
        assert!(
            decode::<PointStamped>(&odd)
                .unwrap_err()
                .contains("not plain CDR")
        );
    }
}
