//! What the service answers, apart from the middleware: one robot's reach, imagine, fk, info and
//! schema replies, and its current posture. The engine only handles requests: every body a
//! request may move is built once at start by the front door ([`Body`], from one
//! [`BodyBuilder`]: for a robot's arms, each arm and both, with the torso frozen or recruited),
//! and a request picks one and reaches through it.
//!
//! - `posture`: the current posture, joint states and a request's start;
//! - `reach`: reach and imagine requests, the body each one moves, how it relaxes;
//! - `follow`: a kinematic-chain schema followed online from observations, and its posterior;
//! - `looks`: where to look next, and the error the followed schema expects at a posture;
//! - `persist`: the followed schema's versions on disk, restored at start, rolled back on request.

mod follow;
mod looks;
mod persist;
mod posture;
mod reach;

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, RwLock};

use super::protocol::*;
use crate::body::{Body, BodyBuilder, Verdict};
use crate::kinematics::Limits;
use crate::{Error, Result};
use follow::Follow;
use posture::{JointStateStats, Posture};

/// One way the body can move: a body built by the front door, and where its joints are among
/// the robot's.
struct Config {
    /// Chains that move (segments with a non-zero admittance).
    chains: Vec<String>,
    torso: bool,
    body: Body,
    /// Index of each of the body's joints in the robot's joint list.
    index: Vec<usize>,
}

impl Config {
    /// The body's joints' values within the robot's posture `q_full`.
    fn local(&self, q_full: &[f64]) -> Vec<f64> {
        self.index.iter().map(|&i| q_full[i]).collect()
    }
    /// `q_full` with the body's joints set to `q`.
    fn global(&self, q_full: &[f64], q: &[f64]) -> Vec<f64> {
        let mut full = q_full.to_vec();
        for (&i, v) in self.index.iter().zip(q) {
            full[i] = *v;
        }
        full
    }
}

/// A robot's answers. Shared by every worker (`&self` everywhere).
pub struct Engine {
    robot: String,
    joints: Vec<String>,
    limits: Vec<Limits>,
    default_start: Vec<f64>,
    /// What every config's body is built from (with the followed schema once it moves).
    builder: BodyBuilder,
    /// Swapped whole when the schema follows the body; a request keeps the set it started with.
    configs: RwLock<Arc<Vec<Config>>>,
    follow: Option<Mutex<Follow>>,
    /// Where the followed schema's versions are kept, and the one the bodies now use.
    versions: Option<super::versions::Versions>,
    version: Mutex<Option<super::versions::VersionRecord>>,
    /// How well the observations agreed, as the follower left it after its last batch.
    agreement: RwLock<Option<ObservedAgreement>>,
    /// The config with every joint and point (fk, info).
    full: usize,
    schema: Option<serde_json::Value>,
    posture: RwLock<Posture>,
    stats: Mutex<JointStateStats>,
    /// Rate at which motions are sampled, for replies and for the trajectory stream (Hz).
    pub trajectory_rate_hz: f64,
}

/// A reach's full result: the reply and, when asked for, the sampled motion.
#[derive(Debug)]
pub struct ReachOutcome {
    /// The reply to the reach query.
    pub reply: ReachReply,
    /// Samples over the robot's joints, for the trajectory stream.
    pub motion: Option<TrajectoryReply>,
}

fn verdict_name(v: Verdict) -> VerdictName {
    match v {
        Verdict::Reached => VerdictName::Reached,
        Verdict::OutOfReach { .. } => VerdictName::OutOfReach,
    }
}

impl Engine {
    /// The engine of the bodies `builder` makes: with [`BodyBuilder::arms`], each arm and both,
    /// the torso frozen or recruited; else its one chain. Each body holds the most restarts a
    /// request may ask for, seeded per body; the robot's posture is the last body's (both arms
    /// and the torso), where reaches start until a joint state comes.
    pub fn new(builder: BodyBuilder) -> Result<Engine> {
        let builder = builder.resolved()?;
        let configs = Engine::configs(&builder)?;
        let full = configs.len() - 1;
        let body = &configs[full].body;
        let default_start = body.start().to_vec();
        let limits = body
            .limits()
            .into_iter()
            .map(|(min, max)| Limits { min, max })
            .collect();
        let schema = body.schema().map(|s| {
            serde_json::json!({
                "robot": s.meta.robot,
                "chain": s.meta.chain,
                "joints": s.meta.joints,
                "outputs": s.meta.outputs,
                "kind": s.kind(),
                "learnt": s.summary(),
                "layers": s.mlp().map(|n| n.sizes()).ok(),
                "training": s.meta.training,
            })
        });
        let follow = body.schema().map(Follow::of).transpose()?.flatten();
        Ok(Engine {
            robot: body.chain().model().name.clone(),
            joints: body.joint_names().into_iter().map(String::from).collect(),
            limits,
            posture: RwLock::new(Posture {
                q: default_start.clone(),
                source: StartSource::Default,
            }),
            default_start,
            builder,
            configs: RwLock::new(Arc::new(configs)),
            follow: follow.map(Mutex::new),
            versions: None,
            version: Mutex::new(None),
            agreement: RwLock::new(None),
            full,
            schema,
            stats: Mutex::new(JointStateStats::default()),
            trajectory_rate_hz: 100.0,
        })
    }

    /// The configs `builder` makes, each body with its joints' places among the last one's
    /// (which has every joint).
    fn configs(builder: &BodyBuilder) -> Result<Vec<Config>> {
        let build = |b: BodyBuilder, i: usize| b.restarts(MAX_RESTARTS).seed(1 + i as u64).build();
        let mut moving: Vec<(Vec<String>, bool, Body)> = Vec::new();
        if builder.spec().arms.is_some() {
            use crate::body::Arms;
            for torso in [false, true] {
                for arms in [Arms::Right, Arms::Left, Arms::Both] {
                    let b = build(builder.clone().arms(arms, torso), moving.len())?;
                    let mut chains: Vec<String> = match arms {
                        Arms::Right => vec!["right_arm".into()],
                        Arms::Left => vec!["left_arm".into()],
                        Arms::Both => vec!["right_arm".into(), "left_arm".into()],
                    };
                    if torso {
                        chains.push("torso".into());
                    }
                    moving.push((chains, torso, b));
                }
            }
        } else {
            let b = build(builder.clone(), 0)?;
            moving.push((vec![b.chain().name().to_string()], false, b));
        }
        let joints: Vec<String> = moving[moving.len() - 1]
            .2
            .joint_names()
            .into_iter()
            .map(String::from)
            .collect();
        moving
            .into_iter()
            .map(|(chains, torso, body)| {
                let index = body
                    .joint_names()
                    .iter()
                    .map(|j| {
                        joints.iter().position(|k| k == j).ok_or_else(|| {
                            Error::Invalid(format!("joint '{j}' is not in the full body"))
                        })
                    })
                    .collect::<Result<Vec<_>>>()?;
                Ok(Config {
                    chains,
                    torso,
                    body,
                    index,
                })
            })
            .collect()
    }

    /// The robot's name.
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// The bodies as they now stand.
    fn bodies(&self) -> Arc<Vec<Config>> {
        self.configs.read().expect("configs lock").clone()
    }

    /// Every joint of the robot, in the order postures list them (`info.joints`).
    pub fn joints(&self) -> &[String] {
        &self.joints
    }

    /// Answers an fk query: every point's position (mm) at `q_rad`, or at the current posture,
    /// by the kinematic description and, with a learnt schema, by the schema.
    pub fn fk(&self, req: &FkRequest) -> std::result::Result<FkReply, FieldError> {
        let configs = self.bodies();
        let q = match &req.q_rad {
            Some(q) => {
                self.check_full("q_rad", q)?;
                q.clone()
            }
            None => self.current(),
        };
        let c = &configs[self.full];
        let err = |e: Error| FieldError::new("q_rad", e.to_string());
        let qn = c.local(&q);
        let named = |x: Vec<[f64; 3]>| -> BTreeMap<String, [f64; 3]> {
            c.body
                .point_names()
                .into_iter()
                .zip(x)
                .map(|(p, x)| (p.to_string(), x.map(|v| v * 1e3)))
                .collect()
        };
        Ok(FkReply {
            joints: self.joints.clone(),
            kinematics_mm: named(c.body.true_fk(&qn).map_err(err)?),
            schema_mm: if self.schema.is_some() {
                named(c.body.fk(&qn).map_err(err)?)
            } else {
                BTreeMap::new()
            },
            q_rad: q,
        })
    }

    /// Answers an info query; `prefix` is the key expressions' prefix the service runs under.
    pub fn info(&self, prefix: &str) -> InfoReply {
        let configs = self.bodies();
        let full = &configs[self.full].body;
        let st = self.stats.lock().expect("stats lock");
        InfoReply {
            robot: self.robot.clone(),
            prefix: prefix.to_string(),
            body: if self.schema.is_some() {
                "schema"
            } else {
                "exact"
            }
            .into(),
            joints: self
                .joints
                .iter()
                .zip(&self.limits)
                .map(|(n, l)| JointInfo {
                    name: n.clone(),
                    min_rad: l.min,
                    max_rad: l.max,
                })
                .collect(),
            chains: full
                .segments()
                .into_iter()
                .map(|(name, joints)| ChainInfo {
                    name: name.to_string(),
                    joints: joints.to_vec(),
                })
                .collect(),
            points: full.point_names().into_iter().map(String::from).collect(),
            default_start_rad: self.default_start.clone(),
            current_rad: self.current(),
            schema: self.schema.clone(),
            trajectory_rate_hz: self.trajectory_rate_hz,
            joint_states_received: st.received,
            joint_states_rejected: st.rejected,
            last_joint_states_error: st.last_error.clone(),
            version: env!("CARGO_PKG_VERSION").into(),
            queries: None,
            instance: None,
        }
    }
}

/// A relaxation's error as a reply's: a deadline names the field `deadline`.
fn run_error(e: Error) -> FieldError {
    match e {
        Error::DeadlinePassed => FieldError::new(
            "deadline",
            "cut off: the query's work ran past the service's deadline (fewer restarts or a \
             shorter tau_s need less)",
        ),
        e => FieldError::new("request", e.to_string()),
    }
}
