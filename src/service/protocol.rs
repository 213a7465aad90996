//! The service's messages, in JSON: what a client sends and what it gets back. Angles are in
//! radians (as ROS's `sensor_msgs/JointState`), positions in millimetres (the schema's unit), times
//! in seconds. Field names carry their unit.
//!
//! Requests are parsed strictly (unknown fields are errors) and then checked against the robot;
//! every rejection names the field it is about (`targets.r_palm[2]`, `start_rad[4]`).

use std::collections::BTreeMap;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Largest request accepted (bytes): far above any real request, small enough that a hostile
/// one costs nothing to refuse.
pub const MAX_REQUEST_BYTES: usize = 64 * 1024;
use crate::body::PoseTolerance;
pub use crate::body::{MAX_TARGET_MM, MAX_TAU_S};
/// Most imagined restarts one request may ask for.
pub const MAX_RESTARTS: usize = 100;
/// Restarts tried while a goal is not reached, when a request does not say.
pub const DEFAULT_RESTARTS: usize = 10;
/// Most trajectory samples one reply may carry.
pub const MAX_TRAJECTORY_SAMPLES: usize = 10_000;

/// Declares a request that relaxes the body: its own fields, then the two every such request
/// shares, where it starts and how long its motion takes.
macro_rules! relaxing_request {
    ($(#[$meta:meta])* pub struct $name:ident { $($fields:tt)* }) => {
        $(#[$meta])*
        pub struct $name {
            $($fields)*
            /// Start posture, one angle per joint of `info.joints` (rad). Default: the current posture.
            #[serde(default)]
            pub start_rad: Option<Vec<f64>>,
            /// Duration of the motion (s, default 1).
            #[serde(default)]
            pub tau_s: Option<f64>,
        }
    };
}

relaxing_request! {
/// `.../reach`: relax the body to goals, from the current posture (the last `joint_states`) or a
/// given one.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ReachRequest {
    /// A target per effector point (mm, the robot's root frame), e.g. `{"r_palm": [-300, 100,
    /// 50]}`; both palms for a bimanual reach. The points are the ones `info` lists.
    #[serde(deserialize_with = "unique_points")]
    pub targets: BTreeMap<String, [f64; 3]>,
    /// Recruit the torso (iCub; default true). False freezes it: the arms alone reach.
    #[serde(default)]
    pub torso: Option<bool>,
    /// Imagined restarts (seeded random postures) tried while the goal is not reached (default
    /// 10). Not used when the motion is executed or returned: a restart would jump.
    #[serde(default)]
    pub restarts: Option<usize>,
    /// Reached when the body model's residual is at most this (mm, default 1). For a pose
    /// goal: the hand point within this of its target (default 0.01 mm).
    #[serde(default)]
    pub tolerance_mm: Option<f64>,
    /// For a pose goal only: the hand within this angle of its orientation (deg, default
    /// 1e-5 rad, about 5.7e-4°).
    #[serde(default)]
    pub tolerance_deg: Option<f64>,
    /// Return the sampled motion in the reply (at the service's trajectory rate).
    #[serde(default)]
    pub trajectory: Option<bool>,
    /// Stream the motion on `.../trajectory`, time-stamped, at the service's rate. A service
    /// run with trust (`serve --tls-root-ca`) executes only what is asked on `.../execute`
    /// (the same request), which only its writers may ask, and refuses this here.
    #[serde(default)]
    pub execute: Option<bool>,
    /// With `execute`: the motion's id (1 to 128 bytes), unique to its caller. An instance
    /// executes an id once; asked again, it answers with the first answer and moves nothing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// A pose goal: the hand's orientation at its target (one target). The body needs markers
    /// on that point: `info.points` lists `<point>+x`, `+y` and `+z` (`serve --pose-goals`).
    /// The relaxation pulls the point and its markers to within 1 mm, then a polish takes the
    /// hand to within `tolerance_mm` and `tolerance_deg` by the body model; the reply's
    /// numbers and trajectory end at the polished posture.
    #[serde(default)]
    pub orientation: Option<OrientationRequest>,
}
}

/// Which way the hand faces: `quaternion_wxyz`, or `hand_axis` with `toward`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct OrientationRequest {
    /// The hand frame's orientation in the root frame, a unit quaternion (w, x, y, z).
    #[serde(default)]
    pub quaternion_wxyz: Option<[f64; 4]>,
    /// One hand axis, `x`, `y`, `z`, `-x`, `-y` or `-z`, pointing along `toward` (root frame);
    /// the hand is free to turn about it.
    #[serde(default)]
    pub hand_axis: Option<String>,
    /// The direction `hand_axis` points along (root frame): finite and non-zero, its length
    /// ignored. Needed with `hand_axis`.
    #[serde(default)]
    pub toward: Option<[f64; 3]>,
}

impl OrientationRequest {
    /// The orientation asked for; the error names the field when neither form (or both) is
    /// given, or a value is refused.
    pub fn orientation(&self) -> Result<crate::body::Orientation, FieldError> {
        use crate::body::Orientation;
        let err = |field: &str, e: crate::Error| FieldError::new(field, e.to_string());
        match (&self.quaternion_wxyz, &self.hand_axis, &self.toward) {
            (Some(q), None, None) => {
                Orientation::quaternion(*q).map_err(|e| err("orientation.quaternion_wxyz", e))
            }
            (None, Some(a), Some(t)) => {
                Orientation::pointing(a, *t).map_err(|e| err("orientation.hand_axis", e))
            }
            _ => Err(FieldError::new(
                "orientation",
                "give quaternion_wxyz, or hand_axis with toward",
            )),
        }
    }
}

relaxing_request! {
/// `.../imagine`: which way of reaching a target works, judged on the body model alone; nothing
/// moves.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ImagineRequest {
    /// One hand target (mm): every chain that could take it is tried, cheapest first (iCub: the
    /// right arm alone, the left arm alone, then each with the torso).
    #[serde(default, deserialize_with = "point_opt")]
    pub target_mm: Option<[f64; 3]>,
    /// Or a goal per point (as in `reach`), tried with the torso frozen, then recruited.
    #[serde(default, deserialize_with = "unique_points_opt")]
    pub targets: Option<BTreeMap<String, [f64; 3]>>,
    /// Imagined restarts tried per option while its goal is not reached (default 10, at most
    /// 100).
    #[serde(default)]
    pub restarts: Option<usize>,
    /// Reached when the body model's residual is at most this (mm, default 1; for a pose goal
    /// the hand point's, default 0.01 mm, as in `reach`).
    #[serde(default)]
    pub tolerance_mm: Option<f64>,
    /// For a pose goal only: the hand within this angle of its orientation (deg, default
    /// 1e-5 rad), as in `reach`.
    #[serde(default)]
    pub tolerance_deg: Option<f64>,
    /// A pose goal, as in `reach`: the hand's orientation at its target. Each option's hand
    /// needs markers (`serve --pose-goals`); with `target_mm`, hands without them are not tried.
    #[serde(default)]
    pub orientation: Option<OrientationRequest>,
}
}

/// `.../fk`: the positions a posture gives.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FkRequest {
    /// One angle per joint of `info.joints` (rad). Default: the current posture.
    #[serde(default)]
    pub q_rad: Option<Vec<f64>>,
}

/// `.../joint_states` (published by the robot's joint server): the current posture. Without
/// `name`, one position per joint of `info.joints`; with it, the named joints only.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct JointStates {
    /// Names of the joints `position_rad` gives, in its order. Default: every joint of
    /// `info.joints`.
    #[serde(default)]
    pub name: Option<Vec<String>>,
    /// Joint positions (rad), in `name` order (or `info.joints` order without it).
    pub position_rad: Vec<f64>,
}

/// A rejected request: the field it is about and why. Sent as the query's error reply.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct ErrorReply {
    /// The request kind (`reach`, `imagine`, `fk`, `info`).
    pub request: String,
    /// Path of the offending field (`targets.r_palm[1]`), or `request` for the whole payload.
    pub field: String,
    /// Why the request was refused.
    pub message: String,
    /// True when the service is shutting down and did not run the request.
    #[serde(default)]
    pub cancelled: bool,
    /// True when the instance had too many queries waiting and did not run the request:
    /// another instance may take it.
    #[serde(default)]
    pub busy: bool,
}

/// How a relaxation ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum VerdictName {
    /// Every goal point ended within the tolerance of its target, in the body model.
    Reached,
    /// The relaxation ended with a goal point farther than the tolerance from its target.
    OutOfReach,
}

/// How sure the body model is where a reach ends: the error its schema expects of the goal's
/// point at the final posture, beside the goal's tolerance. Present only when the schema carries
/// its posterior (a kinematic-chain schema trained from looks; not an MLP or the exact body).
/// An unsure goal that was reached is still reached in the body model: `verdict` says that, and
/// this says the real body may end farther off than the tolerance.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct ExpectedError {
    /// The goal point the figures are of: the one the schema is least sure of.
    pub point: String,
    /// Root mean square of its expected 3-D error (mm).
    pub sigma_mm: f64,
    /// The distance within which its true position lies with probability 0.95 (mm).
    pub p95_mm: f64,
    /// It moves with numbers no look has identified: the error is larger by an unknown amount.
    pub unidentified: bool,
    /// The goal's tolerance it is judged against (mm): the request's `tolerance_mm`.
    pub tolerance_mm: f64,
    /// `p95_mm` exceeds `tolerance_mm`, or `unidentified`.
    pub unsure: bool,
    /// Why it is unsure, in words; absent when sure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

impl From<&crate::body::Sureness> for ExpectedError {
    fn from(s: &crate::body::Sureness) -> ExpectedError {
        ExpectedError {
            point: s.point.clone(),
            sigma_mm: s.sigma_mm,
            p95_mm: s.p95_mm,
            unidentified: s.unidentified,
            tolerance_mm: s.tolerance_mm,
            unsure: s.unsure,
            reason: s.reason(),
        }
    }
}

/// A sampled motion: `q_rad[i]` is the posture at `t_s[i]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct TrajectoryReply {
    /// Sample times from the motion's start (s).
    pub t_s: Vec<f64>,
    /// The posture at each sample time, one angle per joint of `info.joints` (rad).
    pub q_rad: Vec<Vec<f64>>,
}

/// Where a reach started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum StartSource {
    /// `start_rad` of the request.
    Request,
    /// The last `joint_states` received.
    JointStates,
    /// The robot's start posture (no joint state received yet).
    Default,
}

/// The `.../reach` reply: how the relaxation ended, the final posture, and where the goal
/// points are by the body model and by the kinematic description.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct ReachReply {
    /// How the relaxation ended.
    pub verdict: VerdictName,
    /// Largest goal residual in the body model (mm).
    pub residual_mm: f64,
    /// The network's joints (all of `info.joints`), in the order of `q_rad`.
    pub joints: Vec<String>,
    /// The final posture, one angle per entry of `joints` (rad).
    pub q_rad: Vec<f64>,
    /// Each goal point's final position in the body model (the schema's prediction, mm).
    pub predicted_mm: BTreeMap<String, [f64; 3]>,
    /// Each goal point's position by the robot's kinematic description at the final posture
    /// (mm): what the real body would do, if its description is right.
    pub kinematics_mm: BTreeMap<String, [f64; 3]>,
    /// Relaxation steps of the kept relaxation (its motion and equilibrium substeps).
    pub steps: usize,
    /// Imagined restarts taken (0: reached from the start posture).
    pub restarts: usize,
    /// Where the start posture came from.
    pub start: StartSource,
    /// Compute time of the reach (µs), restarts included.
    pub time_us: f64,
    /// Present when the request asked for it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trajectory: Option<TrajectoryReply>,
    /// Id of the motion streamed on `.../trajectory` (when executed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub motion: Option<u64>,
    /// A pose goal's orientation error at the final posture by the kinematic description (deg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation_error_deg: Option<f64>,
    /// The error the schema expects at the goal, and whether it is unsure there; absent
    /// without a posterior.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expected_error: Option<ExpectedError>,
    /// How well the observations lately agreed with the schema; absent when the service follows
    /// no observations or none came yet.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observed: Option<ObservedAgreement>,
    /// The schema version the reach used (`serve --versions DIR`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub schema_version: Option<u64>,
}

/// One way of reaching tried by `imagine`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct ImaginedOption {
    /// The chains that move (`right_arm`, `left_arm`, `torso`, or a robot's chain).
    pub chains: Vec<String>,
    /// The goal points of this option and their targets.
    pub targets: BTreeMap<String, [f64; 3]>,
    /// How this option's relaxation ended.
    pub verdict: VerdictName,
    /// Largest goal residual in the body model (mm).
    pub residual_mm: f64,
    /// Every target lies in the volume the schema was learnt in (within 10 mm; always true
    /// with an exact body). Outside it the schema extrapolates, and a "reached" cannot be
    /// trusted: such an option is never the plan.
    pub within_schema: bool,
    /// The option's final posture, one angle per joint of `info.joints` (rad).
    pub q_rad: Vec<f64>,
    /// Imagined restarts this option took (0: reached from the start posture).
    pub restarts: usize,
    /// Compute time of this option (µs), restarts included.
    pub time_us: f64,
    /// For a pose goal: the angle between the hand's orientation and the goal's, by the
    /// kinematic description at `q_rad` (degrees).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation_error_deg: Option<f64>,
    /// The error the schema expects at this option's end, and whether it is unsure there;
    /// absent without a posterior. An unsure option can still be the plan.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expected_error: Option<ExpectedError>,
}

/// The `.../imagine` reply: every way of reaching tried, and the plan among them.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct ImagineReply {
    /// Some option reaches (within the schema's volume).
    pub reachable: bool,
    /// Index into `options` of the first (cheapest) one that reaches within the schema's volume.
    pub plan: Option<usize>,
    /// The joints the options' postures are over (`info.joints`).
    pub joints: Vec<String>,
    /// The ways of reaching tried, cheapest first.
    pub options: Vec<ImaginedOption>,
    /// Where the start posture came from.
    pub start: StartSource,
}

/// The `.../fk` reply: where every point is at a posture.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct FkReply {
    /// The joints of `q_rad` (`info.joints`).
    pub joints: Vec<String>,
    /// The posture the positions are for (rad).
    pub q_rad: Vec<f64>,
    /// Every point by the robot's kinematic description (mm).
    pub kinematics_mm: BTreeMap<String, [f64; 3]>,
    /// Every point the schema gives, by the schema (mm); empty with an exact body.
    pub schema_mm: BTreeMap<String, [f64; 3]>,
}

/// One joint of the robot and its position limits.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct JointInfo {
    /// The joint's name.
    pub name: String,
    /// Lower position limit (rad).
    pub min_rad: f64,
    /// Upper position limit (rad).
    pub max_rad: f64,
}

/// A part of the body that moves as one (`right_arm`, `torso`) and its joints.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct ChainInfo {
    /// The chain's name.
    pub name: String,
    /// Names of the chain's joints.
    pub joints: Vec<String>,
}

/// The `.../info` reply: the robot, its joints, chains and points, the schema, and what the
/// service has received and answered.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct InfoReply {
    /// The robot's name (`icub`, `staubli-tx90l`, ...).
    pub robot: String,
    /// The key expressions' prefix (`bodyschema/<robot>`).
    pub prefix: String,
    /// "schema" (a learnt body schema) or "exact" (the kinematic description).
    pub body: String,
    /// Every joint a posture lists, in order, with its limits.
    pub joints: Vec<JointInfo>,
    /// The chains the body is made of, with their joints.
    pub chains: Vec<ChainInfo>,
    /// Points a reach may target.
    pub points: Vec<String>,
    /// The robot's start posture (rad), used until a joint state arrives.
    pub default_start_rad: Vec<f64>,
    /// The current posture (rad): the last joint state's, else the start posture.
    pub current_rad: Vec<f64>,
    /// The schema's description (robot, chain, training, RMSE figures); null with an exact body.
    pub schema: Option<serde_json::Value>,
    /// Rate of the trajectory stream (Hz).
    pub trajectory_rate_hz: f64,
    /// Joint state messages applied since start.
    pub joint_states_received: u64,
    /// Joint state messages refused since start.
    pub joint_states_rejected: u64,
    /// Why the last rejected joint state was rejected.
    pub last_joint_states_error: Option<String>,
    /// The bodyschema version the service runs.
    pub version: String,
    /// How the service bounds each query, and what it answered, refused and cut since it
    /// started (null from an engine that no service runs).
    pub queries: Option<QueryStats>,
    /// The answering instance's id in the fleet (null from an engine that no service runs).
    #[serde(default)]
    pub instance: Option<String>,
}

/// The service's bounds on a query and its counts since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, Serialize, JsonSchema)]
pub struct QueryStats {
    /// Each query's deadline from its arrival (ms): work past it is cut off.
    pub deadline_ms: u64,
    /// Largest reply (bytes); a larger one is refused on the field `reply`.
    pub max_reply_bytes: u64,
    /// Queries whose work may exceed this many relaxation steps run on the heavy lane.
    pub heavy_steps: u64,
    /// Queries answered with a result.
    pub answered: u64,
    /// Refused with an error naming a field (a deadline or a reply cap excluded).
    pub rejected: u64,
    /// Cut off by their deadline, while waiting or while running.
    pub cut: u64,
    /// Replies refused for their size.
    pub too_large: u64,
    /// Queries run on the heavy lane.
    pub heavy: u64,
    /// Answered "cancelled" while the service was shutting down.
    pub cancelled: u64,
    /// Answered "busy": too many were waiting.
    pub busy: u64,
    /// Queries whose work panicked, each answered with an error reply.
    pub panics: u64,
}

/// One sample of `.../trajectory`, the command stream of an executed motion.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct TrajectorySample {
    /// The motion this sample belongs to (the reach reply's `motion`).
    pub motion: u64,
    /// Sample number within the motion, from 0.
    pub seq: u64,
    /// Wall-clock time the sample is for (s since the Unix epoch).
    pub stamp_s: f64,
    /// Time since the motion's start (s).
    pub t_s: f64,
    /// The joints of `position_rad` (`info.joints`).
    pub name: Vec<String>,
    /// The commanded posture at `t_s` (rad).
    pub position_rad: Vec<f64>,
    /// The motion's last sample (at t = tau), or the stream was cut short.
    pub last: bool,
    /// The stream was cut short (a newer motion replaced it, or the service is stopping).
    #[serde(default)]
    pub cancelled: bool,
}

/// One observation of the body, published on `<prefix>/observations`: joint readings and where
/// the schema's points were seen. The service follows the body with it (a kinematic-chain schema
/// only); `schema` reports what it did.
#[derive(Debug, Clone, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Observation {
    /// Joint readings (rad; m for a prismatic joint), the schema's joints in order.
    pub joints: Vec<f64>,
    /// Where each of the schema's points was seen (m), in the frame the schema lives in.
    pub seen_m: Vec<[f64; 3]>,
    /// Each seen point's covariance as the sensor states it (m², 3 × 3 rows, symmetric positive
    /// definite; a depth camera's is larger along its rays and for far points). Without it the
    /// follower takes its own noise per axis.
    #[serde(default)]
    pub covariance_m2: Option<Vec<[[f64; 3]; 3]>>,
    /// The observation's id (1 to 128 bytes), unique to its sensor: an instance takes an
    /// observation once, however often it is published or retried.
    #[serde(default)]
    pub id: Option<String>,
    /// The body changed just before this observation, as the robot knows: `tool` (a tool was
    /// grasped or let go) or `any`. An announced change is followed at once; an unannounced
    /// one is judged first, and a large one is quarantined.
    #[serde(default)]
    pub change: Option<String>,
}

/// How well the observations lately agreed with the followed schema: a reach's "reached" is
/// only as good as the schema the observations confirm.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct ObservedAgreement {
    /// Observations judged (the last 32 at most).
    pub recent: u64,
    /// Of those, the ones the followed schema predicted within its gate.
    pub agreeing: u64,
    /// Of those, the ones quarantined (they contradicted the schema beyond what a plausible
    /// change explains).
    pub quarantined: u64,
    /// A change the observations suggest is on trial: the schema used may be out of date.
    pub change_pending: bool,
    /// Fewer than three in four agree (of 8 or more), or a change is on trial.
    pub contradicted: bool,
    /// Why, in words; absent when not contradicted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// The longest observation id.
pub const MAX_OBSERVATION_ID: usize = 128;

/// The schema as it now stands (`<prefix>/schema`): what it is and, for a kinematic-chain
/// schema followed online, its numbers and what the observations did.
#[derive(Debug, Clone, Default, Deserialize, Serialize, JsonSchema)]
pub struct SchemaReply {
    /// chain, learnt (another kind of schema) or exact.
    pub kind: String,
    /// The schema in one line (the exact kinematics, for an exact body).
    pub summary: String,
    /// Whether observations are followed.
    pub follows: bool,
    /// The robot the schema is of (empty unless `follows`).
    pub robot: String,
    /// The schema's joints, in order (empty unless `follows`).
    pub joints: Vec<String>,
    /// The schema's points, in order (empty unless `follows`).
    pub points: Vec<String>,
    /// Per joint: its unit axis at zero posture.
    pub axes: Vec<[f64; 3]>,
    /// Per joint: a point on its axis at zero posture (m).
    pub axis_points_m: Vec<[f64; 3]>,
    /// Per point: where it is at zero posture (m).
    pub effectors_m: Vec<[f64; 3]>,
    /// Observations received, malformed ones included.
    pub observations: u64,
    /// Observations the filter accepted and learnt from.
    pub accepted: u64,
    /// Observations the filter rejected as wild.
    pub rejected: u64,
    /// Changes of the body detected.
    pub changes: u64,
    /// Observations that could not be read (wrong shape, not finite).
    pub malformed: u64,
    /// Observations not taken again: their id had been taken before (not counted above).
    #[serde(default)]
    pub duplicates: u64,
    /// Observations not absorbed because they contradicted the schema beyond what a plausible
    /// change explains (counted in `observations`).
    #[serde(default)]
    pub quarantined: u64,
    /// An unannounced change is on trial: observations are judged by a trial filter, and the
    /// schema served is the one before it.
    #[serde(default)]
    pub change_pending: bool,
    /// The version the bodies now use (`serve --versions DIR`); an observation is safely kept
    /// once `version.observations` counts it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub version: Option<VersionRecord>,
    /// With versions kept, the instance of the fleet that absorbs observations (the live one
    /// with the smallest id); the others take its versions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub leader: Option<String>,
    /// Observations this instance left to the leader (not counted in `observations`).
    #[serde(default)]
    pub left_to_leader: u64,
    /// Observations dropped unread, the oldest first, because they came faster than the
    /// service could follow them (not counted in `observations`).
    #[serde(default)]
    pub dropped: u64,
    /// Why the last observation failed (malformed, or the networks could not be rebuilt).
    pub last_error: Option<String>,
}

/// Most postures one `next_looks` query may ask for.
pub const MAX_NEXT_LOOKS: usize = 20;

/// `.../next_looks`: where to look from next, for a kinematic-chain schema the service follows:
/// the postures whose looks would most reduce the error the schema expects over the focus
/// ranges, from the service's posterior (the schema file's, with every observation absorbed
/// since). Move the robot there and publish what its encoders read and its camera saw on
/// `.../observations`: the next answer, and `predicted_error`, reflect it.
#[derive(Debug, Clone, PartialEq, Default, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NextLooksRequest {
    /// How many postures (default 1, at most 20), chosen greedily as a batch.
    #[serde(default)]
    pub count: Option<usize>,
    /// Where the schema should be good: a range [min, max] (rad, or m for a prismatic joint)
    /// per joint, by name, within its limits; joints not named keep their limits. The chosen
    /// postures may lie anywhere within the limits.
    #[serde(default)]
    pub focus_rad: Option<BTreeMap<String, [f64; 2]>>,
    /// The points whose prediction the looks should improve, by name (default: every point
    /// the schema sees). With a marker board on the hand, the hand alone.
    #[serde(default)]
    pub focus_points: Option<Vec<String>>,
    /// The links' radius (mm, above 0 and under 1,000): the postures keep the description's
    /// links, capsules of this radius, clear of one another. Default: not checked.
    #[serde(default)]
    pub link_radius_mm: Option<f64>,
}

/// One posture to look from.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct NextLook {
    /// The posture, one value per entry of the reply's `joints` (rad, or m): the order an
    /// observation's `joints` takes.
    pub q_rad: Vec<f64>,
    /// The same posture by joint name.
    pub position_rad: BTreeMap<String, f64>,
    /// What the look is expected to take off the mean prediction variance over the focus
    /// postures (mm², summed over the points).
    pub gain_mm2: f64,
}

/// The `.../next_looks` reply.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct NextLooksReply {
    /// The schema's joints, the order of each look's `q_rad`.
    pub joints: Vec<String>,
    /// The postures to look from, the most informative first.
    pub looks: Vec<NextLook>,
    /// Looks the posterior holds: the schema file's, then the observations absorbed since.
    pub posterior_looks: usize,
}

/// `.../predicted_error`: the error the followed schema expects of each of its points at a
/// posture, from the service's posterior.
#[derive(Debug, Clone, PartialEq, Default, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PredictedErrorRequest {
    /// The posture, every one of the schema's joints by name (rad, or m), within its limits.
    /// Default: the current posture.
    #[serde(default)]
    pub q_rad: Option<BTreeMap<String, f64>>,
}

/// The error a schema expects of one point.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct PointErrorReply {
    /// Root mean square of its expected 3-D error (mm).
    pub sigma_mm: f64,
    /// The distance within which its true position lies with probability 0.95 (mm).
    pub p95_mm: f64,
    /// It moves with numbers no look has identified: the error is larger by an unknown amount.
    pub unidentified: bool,
}

/// The `.../predicted_error` reply.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
pub struct PredictedErrorReply {
    /// The schema's joints, the order of `q_rad`.
    pub joints: Vec<String>,
    /// The posture the errors are at (rad, or m).
    pub q_rad: Vec<f64>,
    /// Each of the schema's points' expected error, by name.
    pub points: BTreeMap<String, PointErrorReply>,
    /// Looks the posterior holds: the schema file's, then the observations absorbed since.
    pub posterior_looks: usize,
    /// Numbers a seen position can tell apart, and how many the looks identify.
    pub numbers: usize,
    /// The rank of the identification Jacobian over those numbers.
    pub rank: usize,
    /// Each direction the looks leave unidentified, named by the parts it moves.
    pub unidentified: Vec<String>,
}

/// Every message, for the JSON Schema file.
#[derive(JsonSchema)]
#[allow(dead_code)]
pub struct Protocol {
    /// The payload of a `.../reach` query.
    pub reach_request: ReachRequest,
    /// The reply to `.../reach`.
    pub reach_reply: ReachReply,
    /// The payload of an `.../imagine` query.
    pub imagine_request: ImagineRequest,
    /// The reply to `.../imagine`.
    pub imagine_reply: ImagineReply,
    /// The payload of an `.../fk` query.
    pub fk_request: FkRequest,
    /// The reply to `.../fk`.
    pub fk_reply: FkReply,
    /// The reply to `.../info` (which takes an empty payload).
    pub info_reply: InfoReply,
    /// A message on `.../joint_states`, from the robot's joint server.
    pub joint_states: JointStates,
    /// A message on `.../observations`.
    pub observation: Observation,
    /// The payload of a `.../next_looks` query.
    pub next_looks_request: NextLooksRequest,
    /// The reply to `.../next_looks`.
    pub next_looks_reply: NextLooksReply,
    /// The payload of a `.../predicted_error` query.
    pub predicted_error_request: PredictedErrorRequest,
    /// The reply to `.../predicted_error`.
    pub predicted_error_reply: PredictedErrorReply,
    /// The reply to `.../schema`.
    pub schema_reply: SchemaReply,
    /// A message on `.../trajectory`, the stream of an executed motion.
    pub trajectory_sample: TrajectorySample,
    /// The reply to `.../versions` (which takes an empty payload).
    pub versions_reply: VersionsReply,
    /// The payload of a `.../rollback` query.
    pub rollback_request: RollbackRequest,
    /// The reply to `.../rollback`: the version made.
    pub rollback_reply: VersionRecord,
    /// The error reply to any query.
    pub error_reply: ErrorReply,
}

pub use super::versions::VersionRecord;

/// The `.../versions` reply: the followed schema's versions kept (`serve --versions DIR`).
#[derive(Debug, Clone, PartialEq, Default, Deserialize, Serialize, JsonSchema)]
pub struct VersionsReply {
    /// The version the bodies now use.
    pub current: Option<VersionRecord>,
    /// The versions kept, oldest first (a damaged one is left out).
    pub versions: Vec<VersionRecord>,
}

/// `.../rollback`: go back to a kept version. It becomes a new version (its parent the one
/// gone back to) and the service follows it from then on. A writer's request under trust.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RollbackRequest {
    /// The version to go back to (`versions` lists them).
    pub version: u64,
}

/// The protocol's JSON Schema (draft 2020-12), as the repository's
/// `protocol/bodyschema-service.schema.json` holds it.
pub fn json_schema() -> String {
    let schema = schemars::schema_for!(Protocol);
    let mut s = serde_json::to_string_pretty(&schema).expect("a schema serialises");
    s.push('\n');
    s
}

/// A request that cannot be run: which field, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    /// Path of the offending field (`targets.r_palm[2]`), or `request` for the whole payload.
    pub field: String,
    /// Why the request is refused.
    pub message: String,
}

impl FieldError {
    /// A refusal of `field`, for the reason `message`.
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> FieldError {
        FieldError {
            field: field.into(),
            message: message.into(),
        }
    }
}

impl std::fmt::Display for FieldError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

/// Refuses a request of `len` bytes past [`MAX_REQUEST_BYTES`], before it is read.
pub fn check_size(len: usize) -> Result<(), FieldError> {
    if len > MAX_REQUEST_BYTES {
        return Err(FieldError::new(
            "request",
            format!("{len} bytes is more than the {MAX_REQUEST_BYTES} accepted"),
        ));
    }
    Ok(())
}

/// Parses a JSON payload strictly. An empty payload reads as `{}` (a request with every field
/// defaulted, e.g. `info` or `fk` of the current posture).
pub fn parse<T: serde::de::DeserializeOwned>(payload: &[u8]) -> Result<T, FieldError> {
    check_size(payload.len())?;
    let text = std::str::from_utf8(payload)
        .map_err(|e| FieldError::new("request", format!("not UTF-8 text: {e}")))?;
    let text = if text.trim().is_empty() { "{}" } else { text };
    let de = &mut serde_json::Deserializer::from_str(text);
    let value = serde_path_to_error::deserialize(&mut *de).map_err(|e| {
        let path = e.path().to_string();
        // A top-level array's path ("[0]") is not a field: the request itself is wrong.
        let field = if path == "." || path.is_empty() || path.starts_with('[') {
            "request".to_string()
        } else {
            path
        };
        // Both quote the peer's text (a map key, an unknown field's name).
        let clip = |t: &str| crate::logs::clip(t).into_owned();
        FieldError::new(clip(&field), clip(&e.into_inner().to_string()))
    })?;
    // One JSON value and nothing after it (a second object, a NUL).
    de.end().map_err(|e| {
        FieldError::new(
            "request",
            format!("data after the JSON value ({e}): send one object"),
        )
    })?;
    Ok(value)
}

/// A point: exactly three numbers (x, y, z).
struct Point3([f64; 3]);

impl<'de> Deserialize<'de> for Point3 {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Point3, D::Error> {
        struct Seq;
        impl<'de> serde::de::Visitor<'de> for Seq {
            type Value = Point3;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a point: 3 values [x, y, z]")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut s: A) -> Result<Point3, A::Error> {
                let mut p = [0.0; 3];
                let mut n = 0;
                while let Some(v) = s.next_element::<f64>()? {
                    if n < 3 {
                        p[n] = v;
                    }
                    n += 1;
                }
                if n != 3 {
                    return Err(serde::de::Error::custom(format!(
                        "a point expects 3 values [x, y, z], got {n}"
                    )));
                }
                Ok(Point3(p))
            }
        }
        d.deserialize_seq(Seq)
    }
}

fn point_opt<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<[f64; 3]>, D::Error> {
    Ok(Option::<Point3>::deserialize(d)?.map(|p| p.0))
}

/// Points by name, each named once (a JSON object may repeat a key; the last would win).
fn unique_points<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<BTreeMap<String, [f64; 3]>, D::Error> {
    struct Points;
    impl<'de> serde::de::Visitor<'de> for Points {
        type Value = BTreeMap<String, [f64; 3]>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("an object of points by name, each [x, y, z] (mm)")
        }
        fn visit_map<A: serde::de::MapAccess<'de>>(
            self,
            mut m: A,
        ) -> Result<Self::Value, A::Error> {
            let mut out = BTreeMap::new();
            while let Some(name) = m.next_key::<String>()? {
                let p: Point3 = m.next_value()?;
                if out.contains_key(&name) {
                    return Err(serde::de::Error::custom(format!(
                        "point '{name}' is given twice"
                    )));
                }
                out.insert(name, p.0);
            }
            Ok(out)
        }
    }
    d.deserialize_map(Points)
}

fn unique_points_opt<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<Option<BTreeMap<String, [f64; 3]>>, D::Error> {
    struct Wrap(BTreeMap<String, [f64; 3]>);
    impl<'de> Deserialize<'de> for Wrap {
        fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Wrap, D::Error> {
            unique_points(d).map(Wrap)
        }
    }
    Ok(Option::<Wrap>::deserialize(d)?.map(|w| w.0))
}

/// Checks a target (mm): finite and within [`MAX_TARGET_MM`].
pub fn check_target(field: &str, t: &[f64; 3]) -> Result<(), FieldError> {
    for (k, v) in t.iter().enumerate() {
        if !v.is_finite() || v.abs() > MAX_TARGET_MM {
            return Err(FieldError::new(
                format!("{field}[{k}]"),
                format!("{v:e} mm is not a finite coordinate within ±{MAX_TARGET_MM:e} mm"),
            ));
        }
    }
    Ok(())
}

/// The motion's duration: default 1 s, within (0, [`MAX_TAU_S`]].
pub fn check_tau(tau: Option<f64>) -> Result<f64, FieldError> {
    let tau = tau.unwrap_or(1.0);
    if !(tau.is_finite() && tau > 0.0 && tau <= MAX_TAU_S) {
        return Err(FieldError::new(
            "tau_s",
            format!("{tau:e} s is not a duration in (0, {MAX_TAU_S}] s"),
        ));
    }
    Ok(tau)
}

/// The imagined restarts a request asks for: default [`DEFAULT_RESTARTS`], at most
/// [`MAX_RESTARTS`].
pub fn check_restarts(r: Option<usize>) -> Result<usize, FieldError> {
    let r = r.unwrap_or(DEFAULT_RESTARTS);
    if r > MAX_RESTARTS {
        return Err(FieldError::new(
            "restarts",
            format!("{r} is more than the {MAX_RESTARTS} allowed"),
        ));
    }
    Ok(r)
}

/// A pose goal's tolerance: the hand point within `mm` of its target (default 1e-5 m) and
/// within `deg` of its orientation (default 1e-5 rad), each refused as
/// [`PoseTolerance::validate`] refuses it, on its own field.
pub fn check_pose_tolerance(
    mm: Option<f64>,
    deg: Option<f64>,
) -> Result<PoseTolerance, FieldError> {
    let d = PoseTolerance::default();
    let t = PoseTolerance::mm_deg(mm, deg);
    let only = |field: &str, v: Option<f64>, unit: &str, alone: PoseTolerance| {
        alone.validate().map_err(|e| {
            let v = v.unwrap_or(f64::NAN);
            FieldError::new(field, format!("{v:e} {unit}: {e}"))
        })
    };
    only(
        "tolerance_mm",
        mm,
        "mm",
        PoseTolerance {
            orientation_rad: d.orientation_rad,
            ..t
        },
    )?;
    only(
        "tolerance_deg",
        deg,
        "deg",
        PoseTolerance {
            position_m: d.position_m,
            ..t
        },
    )?;
    Ok(t)
}

/// The reach tolerance (mm): default 1, within (0, 1000] mm.
pub fn check_tolerance(t: Option<f64>) -> Result<f64, FieldError> {
    let t = t.unwrap_or(1.0);
    if !(t.is_finite() && t > 0.0 && t <= 1000.0) {
        return Err(FieldError::new(
            "tolerance_mm",
            format!("{t:e} mm is not a tolerance in (0, 1000] mm"),
        ));
    }
    Ok(t)
}
