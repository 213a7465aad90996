//! What the service computes, apart from the middleware: one robot's reach, imagine, fk and info
//! answers, and its current posture. Every network a request may need is built once at start
//! (iCub: each arm and both, with the torso frozen or recruited); a request only relaxes.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, RwLock};
use std::time::Instant;

use super::protocol::*;
use crate::body::Body;
use crate::kinematics::{Chain, Model, Side};
use crate::pmp::batch::{BatchParams, Goal, reach_all};
use crate::pmp::orientation::Orientation;
use crate::pmp::preset::{Arms, Knowledge, Twin};
use crate::pmp::{
    Attractor, Fields, JointField, RelaxParams, Relaxation, Stiffness, TimeBase, Trajectory,
    Verdict,
};
use crate::tasks::known::{self, Box6};
use crate::tasks::planner::{PlanParams, ReachOption, ReachPlanner, Trust};
use crate::{Error, Result};

/// One way the body can move: a network, its exact twin, and which of the robot's joints it has.
struct Config {
    /// Chains that move (segments with a non-zero admittance).
    chains: Vec<String>,
    torso: bool,
    /// Shared with the planner's options of each imagination.
    twin: Arc<Twin>,
    /// Index of each network joint in the robot's joint list.
    index: Vec<usize>,
    /// Imagined restart postures (network joints), seeded.
    restarts: Arc<[Vec<f64>]>,
}

/// The current posture and where it came from.
struct Posture {
    q: Vec<f64>,
    source: StartSource,
}

#[derive(Default)]
struct JointStateStats {
    received: u64,
    rejected: u64,
    last_error: Option<String>,
}

/// One way to move before it is a [`Config`]: the chains that move, the torso, the networks.
type Moving = (Vec<String>, bool, Body);

/// What the engine's networks are built from, to rebuild them when the schema follows the body.
#[derive(Clone)]
enum EngineBody {
    TwoArms(Arc<Model>),
    Chain(Chain),
}

/// A kinematic-chain schema followed online from observations.
struct Follow {
    schema: crate::schema::Schema,
    adapter: crate::schema::adapt::ChainAdapter,
    observations: u64,
    accepted: u64,
    rejected: u64,
    changes: u64,
    malformed: u64,
    last_error: Option<String>,
}

/// A robot's answers. Shared by every worker (`&self` everywhere).
pub struct Engine {
    robot: String,
    joints: Vec<String>,
    limits: Vec<crate::kinematics::Limits>,
    default_start: Vec<f64>,
    body: EngineBody,
    /// Swapped whole when the schema follows the body; a request keeps the set it started with.
    configs: RwLock<Arc<Vec<Config>>>,
    follow: Option<Mutex<Follow>>,
    /// The config with every joint and point (fk, info).
    full: usize,
    schema: Option<serde_json::Value>,
    learnt: bool,
    /// Where the schema is trusted (`tasks::known`): for the right hand's points (and those of
    /// a robot without sides), and for the left's, by the mirror rule.
    trusted: (Option<Box6>, Option<Box6>),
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
    /// A robot's two arms and its torso ([`Model::two_arms`], the iCub's in any version),
    /// through `knowledge`.
    pub fn two_arms(model: &Arc<Model>, knowledge: &Knowledge) -> Result<Engine> {
        Engine::assemble(EngineBody::TwoArms(model.clone()), knowledge)
    }

    /// One chain of any robot.
    pub fn chain(chain: &Chain, knowledge: &Knowledge) -> Result<Engine> {
        Engine::assemble(EngineBody::Chain(chain.clone()), knowledge)
    }

    /// The bodies it may move with, which of them has every joint, and the default start: each
    /// built by the front door ([`Body`]), which sets the start posture, the babbling ranges and
    /// the restarts (seeded per body).
    fn bodies(body: &EngineBody, knowledge: &Knowledge) -> Result<(Vec<Moving>, usize, Vec<f64>)> {
        let build = |b: crate::body::BodyBuilder, i: usize| {
            b.knowledge(knowledge)
                .restarts(MAX_RESTARTS)
                .seed(1 + i as u64)
                .build()
        };
        match body {
            EngineBody::TwoArms(model) => {
                let mut configs: Vec<Moving> = Vec::new();
                for torso in [false, true] {
                    for arms in [Arms::Right, Arms::Left, Arms::Both] {
                        let b = build(Body::of_model(model).arms(arms, torso), configs.len())?;
                        let mut chains: Vec<String> = match arms {
                            Arms::Right => vec!["right_arm".into()],
                            Arms::Left => vec!["left_arm".into()],
                            Arms::Both => vec!["right_arm".into(), "left_arm".into()],
                        };
                        if torso {
                            chains.push("torso".into());
                        }
                        configs.push((chains, torso, b));
                    }
                }
                let full = configs.len() - 1;
                let start = configs[full].2.start().to_vec();
                Ok((configs, full, start))
            }
            EngineBody::Chain(chain) => {
                let b = build(Body::of_chain(chain), 0)?;
                let start = b.start().to_vec();
                Ok((vec![(vec![chain.name().to_string()], false, b)], 0, start))
            }
        }
    }

    /// The configs of `bodies`, each with its joints' places in `joints` and its restarts.
    fn configs_of(bodies: Vec<Moving>, joints: &[String]) -> Result<Vec<Config>> {
        bodies
            .into_iter()
            .map(|(chains, torso, body)| {
                let twin = body.twin().clone();
                let index = twin
                    .body
                    .joints
                    .iter()
                    .map(|j| {
                        joints.iter().position(|k| k == j).ok_or_else(|| {
                            Error::Invalid(format!("joint '{j}' is not in the full network"))
                        })
                    })
                    .collect::<Result<Vec<_>>>()?;
                Ok(Config {
                    chains,
                    torso,
                    twin: Arc::new(twin),
                    index,
                    restarts: body.restart_postures().to_vec().into(),
                })
            })
            .collect()
    }

    fn assemble(body: EngineBody, knowledge: &Knowledge) -> Result<Engine> {
        let (bodies, full, default_start) = Engine::bodies(&body, knowledge)?;
        let joints = bodies[full].2.twin().body.joints.clone();
        let limits = bodies[full].2.twin().body.limits.clone();
        let robot = match &body {
            EngineBody::TwoArms(m) => m.name.clone(),
            EngineBody::Chain(c) => c.model().name.clone(),
        };
        let configs = Engine::configs_of(bodies, &joints)?;
        let follow = match knowledge {
            Knowledge::Schema(s) => match &s.map {
                crate::schema::SchemaMap::Chain(c) => Some(Mutex::new(Follow {
                    adapter: crate::schema::adapt::ChainAdapter::new(
                        c.clone(),
                        crate::schema::adapt::AdaptParams::default(),
                    )?,
                    schema: (**s).clone(),
                    observations: 0,
                    accepted: 0,
                    rejected: 0,
                    changes: 0,
                    malformed: 0,
                    last_error: None,
                })),
                _ => None,
            },
            Knowledge::Exact => None,
        };
        let trusted = match (&body, knowledge) {
            (EngineBody::TwoArms(m), Knowledge::Schema(_)) => {
                known::arm_boxes(knowledge, m.two_arms()?)
            }
            (EngineBody::Chain(_), Knowledge::Schema(s)) => {
                let b = crate::schema::eval::training_box_mm(s);
                (b, b)
            }
            (_, Knowledge::Exact) => (None, None),
        };
        let (schema, learnt) = match knowledge {
            Knowledge::Exact => (None, false),
            Knowledge::Schema(s) => (
                Some(serde_json::json!({
                    "robot": s.meta.robot,
                    "chain": s.meta.chain,
                    "joints": s.meta.joints,
                    "outputs": s.meta.outputs,
                    "kind": s.kind(),
                    "learnt": s.summary(),
                    "layers": s.mlp().map(|n| n.sizes()).ok(),
                    "training": s.meta.training,
                })),
                true,
            ),
        };
        Ok(Engine {
            robot,
            body,
            follow,
            posture: RwLock::new(Posture {
                q: default_start.clone(),
                source: StartSource::Default,
            }),
            joints,
            limits,
            default_start,
            configs: RwLock::new(Arc::new(configs)),
            full,
            schema,
            learnt,
            trusted,
            stats: Mutex::new(JointStateStats::default()),
            trajectory_rate_hz: 100.0,
        })
    }

    /// Where the schema is trusted for `point` (its training volume, [`known::within`] widens
    /// it by [`known::MARGIN_MM`]; the left arm's by the mirror rule). `None`: everywhere (an
    /// exact body or an unknown volume).
    fn trusted_for(&self, point: &str) -> Option<Box6> {
        match &self.body {
            EngineBody::TwoArms(m) if m.side_of_frame(point) == Some(Side::Left) => self.trusted.1,
            _ => self.trusted.0,
        }
    }

    /// The robot's name.
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// The networks as they now stand.
    fn configs(&self) -> Arc<Vec<Config>> {
        self.configs.read().expect("configs lock").clone()
    }

    /// Take one observation of the body (the schema's joints and its points as seen) and follow
    /// it; the networks are rebuilt from the followed schema. Refused without a chain schema.
    pub fn observe(&self, payload: &[u8]) -> std::result::Result<(), FieldError> {
        self.observe_all([payload])
            .pop()
            .expect("one result per observation")
    }

    /// [`Engine::observe`] for observations in the order given, with the networks rebuilt once,
    /// after the last one that moved the schema: a burst costs one rebuild. One result each.
    pub fn observe_all<'p>(
        &self,
        payloads: impl IntoIterator<Item = &'p [u8]>,
    ) -> Vec<std::result::Result<(), FieldError>> {
        let Some(follow) = &self.follow else {
            let no = || {
                Err(FieldError::new(
                    "observations",
                    "this service's body is not a kinematic-chain schema; it cannot follow the body",
                ))
            };
            return payloads.into_iter().map(|_| no()).collect();
        };
        let mut f = follow.lock().expect("follow lock");
        let mut results = Vec::new();
        // The observation after which the schema last moved, to carry a failed rebuild.
        let mut moved = None;
        for payload in payloads {
            match Engine::observe_one(&mut f, payload) {
                Ok(true) => {
                    moved = Some(results.len());
                    results.push(Ok(()));
                }
                Ok(false) => results.push(Ok(())),
                Err(e) => results.push(Err(e)),
            }
        }
        let Some(last) = moved else {
            return results;
        };
        let mut schema = f.schema.clone();
        schema.map = crate::schema::SchemaMap::Chain(f.adapter.schema().clone());
        let knowledge = Knowledge::Schema(Box::new(schema.clone()));
        let rebuilt = Engine::bodies(&self.body, &knowledge)
            .and_then(|(t, _, _)| Engine::configs_of(t, &self.joints));
        match rebuilt {
            Ok(configs) => {
                *self.configs.write().expect("configs lock") = Arc::new(configs);
                f.schema = schema;
            }
            Err(e) => {
                f.last_error = Some(e.to_string());
                results[last] = Err(FieldError::new("observations", e.to_string()));
            }
        }
        results
    }

    /// Feeds one observation to the filter and counts it; whether the schema moved.
    fn observe_one(f: &mut Follow, payload: &[u8]) -> std::result::Result<bool, FieldError> {
        let result = (|| {
            let obs: Observation = parse(payload)?;
            let (n, p) = (f.schema.meta.joints.len(), f.schema.points().len());
            if obs.joints.len() != n {
                return Err(FieldError::new(
                    "joints",
                    format!(
                        "{} values given; the schema's joints are {n} ({})",
                        obs.joints.len(),
                        f.schema.meta.joints.join(", ")
                    ),
                ));
            }
            if obs.seen_m.len() != p {
                return Err(FieldError::new(
                    "seen_m",
                    format!(
                        "{} points given; the schema's points are {p} ({})",
                        obs.seen_m.len(),
                        f.schema.points().join(", ")
                    ),
                ));
            }
            let seen: Vec<f64> = obs.seen_m.iter().flatten().copied().collect();
            f.adapter
                .observe(&obs.joints, &seen)
                .map_err(|e| FieldError::new("observations", e.to_string()))
        })();
        f.observations += 1;
        let step = match result {
            Ok(step) => step,
            Err(e) => {
                f.malformed += 1;
                // The peer's text in it is clipped where it is quoted; this bounds the rest.
                let why = format!("{}: {}", e.field, e.message);
                f.last_error = Some(crate::logs::clip_to(&why, 1024).into_owned());
                return Err(e);
            }
        };
        f.changes += u64::from(step.change);
        if step.accepted {
            f.accepted += 1;
        } else {
            f.rejected += 1;
        }
        Ok(step.accepted || step.change)
    }

    /// The schema as it now stands, and what following the body has done.
    pub fn schema_reply(&self) -> SchemaReply {
        let Some(follow) = &self.follow else {
            return SchemaReply {
                kind: if self.learnt {
                    "learnt".into()
                } else {
                    "exact".into()
                },
                summary: self
                    .schema
                    .as_ref()
                    .and_then(|s| s["learnt"].as_str())
                    .unwrap_or("the exact kinematics")
                    .to_string(),
                follows: false,
                ..SchemaReply::default()
            };
        };
        let f = follow.lock().expect("follow lock");
        let c = f.adapter.schema();
        SchemaReply {
            kind: "chain".into(),
            summary: f.schema.summary(),
            follows: true,
            robot: f.schema.meta.robot.clone(),
            joints: f.schema.meta.joints.clone(),
            points: f.schema.points(),
            axes: c.joints.iter().map(|j| j.axis.into()).collect(),
            axis_points_m: c.joints.iter().map(|j| j.point.into()).collect(),
            effectors_m: c.effectors.iter().map(|e| e.point.into()).collect(),
            observations: f.observations,
            accepted: f.accepted,
            rejected: f.rejected,
            changes: f.changes,
            malformed: f.malformed,
            // Observations are dropped before the engine sees them: the service counts those.
            dropped: 0,
            last_error: f.last_error.clone(),
        }
    }

    /// Every joint of the robot, in the order postures list them (`info.joints`).
    pub fn joints(&self) -> &[String] {
        &self.joints
    }

    /// The current posture (rad, `info.joints` order).
    pub fn current(&self) -> Vec<f64> {
        self.posture.read().expect("posture lock").q.clone()
    }

    /// Checks a full posture against the limits; `field` names it in errors.
    fn check_full(&self, field: &str, q: &[f64]) -> std::result::Result<(), FieldError> {
        if q.len() != self.joints.len() {
            return Err(FieldError::new(
                field,
                format!(
                    "{} values given; the robot's joints are {} ({})",
                    q.len(),
                    self.joints.len(),
                    self.joints.join(", ")
                ),
            ));
        }
        for (i, ((v, l), name)) in q.iter().zip(&self.limits).zip(&self.joints).enumerate() {
            if !v.is_finite() || !l.contains(*v) {
                return Err(FieldError::new(
                    format!("{field}[{i}]"),
                    format!(
                        "{v} rad for {name} is outside its limits [{:.4}, {:.4}] rad",
                        l.min, l.max
                    ),
                ));
            }
        }
        Ok(())
    }

    fn start(
        &self,
        given: &Option<Vec<f64>>,
    ) -> std::result::Result<(Vec<f64>, StartSource), FieldError> {
        match given {
            Some(q) => {
                self.check_full("start_rad", q)?;
                Ok((q.clone(), StartSource::Request))
            }
            None => {
                let p = self.posture.read().expect("posture lock");
                Ok((p.q.clone(), p.source))
            }
        }
    }

    /// Applies a joint state message and returns it as read; a bad one changes nothing and is
    /// counted.
    pub fn joint_states(&self, payload: &[u8]) -> std::result::Result<JointStates, FieldError> {
        let r = self.apply_joint_states(payload);
        let mut st = self.stats.lock().expect("stats lock");
        match &r {
            Ok(_) => st.received += 1,
            Err(e) => {
                st.rejected += 1;
                // The peer's text in it is clipped where it is quoted; this bounds the rest.
                st.last_error = Some(crate::logs::clip_to(&e.to_string(), 1024).into_owned());
            }
        }
        r
    }

    fn apply_joint_states(&self, payload: &[u8]) -> std::result::Result<JointStates, FieldError> {
        let js: JointStates = parse(payload)?;
        let mut q = self.current();
        match &js.name {
            None => {
                self.check_full("position_rad", &js.position_rad)?;
                q.clone_from(&js.position_rad);
            }
            Some(names) => {
                let mut seen = std::collections::HashSet::with_capacity(names.len());
                for (i, n) in names.iter().enumerate() {
                    if !seen.insert(n.as_str()) {
                        return Err(FieldError::new(
                            format!("name[{i}]"),
                            format!("joint '{}' is named twice", crate::logs::clip(n)),
                        ));
                    }
                }
                if names.len() != js.position_rad.len() {
                    return Err(FieldError::new(
                        "position_rad",
                        format!(
                            "{} positions for {} names",
                            js.position_rad.len(),
                            names.len()
                        ),
                    ));
                }
                for (k, (n, v)) in names.iter().zip(&js.position_rad).enumerate() {
                    let i = self.joints.iter().position(|j| j == n).ok_or_else(|| {
                        FieldError::new(
                            format!("name[{k}]"),
                            format!(
                                "'{}' is not a joint of {}",
                                crate::logs::clip(n),
                                self.robot
                            ),
                        )
                    })?;
                    let l = self.limits[i];
                    if !v.is_finite() || !l.contains(*v) {
                        return Err(FieldError::new(
                            format!("position_rad[{k}]"),
                            format!(
                                "{v} rad for {n} is outside its limits [{:.4}, {:.4}] rad",
                                l.min, l.max
                            ),
                        ));
                    }
                    q[i] = *v;
                }
            }
        }
        let mut p = self.posture.write().expect("posture lock");
        p.q = q;
        p.source = StartSource::JointStates;
        drop(p);
        Ok(js)
    }

    /// The config whose points cover `keys` with the fewest points, torso as asked.
    fn config_for(
        &self,
        keys: &[&String],
        torso: bool,
        field: &str,
    ) -> std::result::Result<usize, FieldError> {
        let configs = self.configs();
        if keys.is_empty() {
            return Err(FieldError::new(field, "no target given"));
        }
        let mut best: Option<usize> = None;
        for (i, c) in configs.iter().enumerate() {
            if c.torso != torso && configs.iter().any(|d| d.torso == torso) {
                continue;
            }
            if keys.iter().all(|k| c.twin.body.points.contains(k))
                && best.is_none_or(|b| configs[b].twin.body.points.len() > c.twin.body.points.len())
            {
                best = Some(i);
            }
        }
        best.ok_or_else(|| {
            let known = &configs[self.full].twin.body.points;
            let bad = keys
                .iter()
                .find(|k| !known.contains(k))
                .map(|k| k.as_str())
                .unwrap_or("");
            FieldError::new(
                format!("{field}.{bad}"),
                format!(
                    "'{bad}' is not a point the body can reach with (points: {})",
                    known.join(", ")
                ),
            )
        })
    }

    fn relax_params(
        &self,
        tau: f64,
        tolerance: f64,
        steps: usize,
        deadline: Option<Instant>,
        pose: bool,
    ) -> RelaxParams {
        let d = RelaxParams::default();
        RelaxParams {
            time_base: TimeBase::minimum_jerk(tau).expect("tau checked"),
            steps,
            reach_tolerance_mm: tolerance,
            deadline,
            // Turning the hand far takes more equilibrium substeps than moving it.
            equilibrium_steps: if pose { 100 } else { d.equilibrium_steps },
            ..d
        }
    }

    /// Samples of a motion of `tau` s at `rate` Hz, refused beyond what one motion may carry.
    fn motion_steps(tau: f64, rate: f64) -> std::result::Result<usize, FieldError> {
        let samples = (tau * rate).ceil();
        if samples >= MAX_TRAJECTORY_SAMPLES as f64 {
            return Err(FieldError::new(
                "tau_s",
                format!(
                    "{tau} s at {rate} Hz is {samples} samples; a motion carries fewer than \
                     {MAX_TRAJECTORY_SAMPLES} (shorten tau_s)"
                ),
            ));
        }
        Ok((samples as usize).max(4))
    }

    /// A pose goal's targets: the hand's, and its markers' where `o` puts them (the lever from
    /// the description at `q_full`). Also the orientation and the hand point, for the reply.
    #[allow(clippy::type_complexity)]
    fn pose_targets(
        &self,
        targets: &BTreeMap<String, [f64; 3]>,
        o: &OrientationRequest,
        q_full: &[f64],
        torso: bool,
    ) -> std::result::Result<(BTreeMap<String, [f64; 3]>, (Orientation, String)), FieldError> {
        let orientation = o.orientation()?;
        let [(point, at)] = targets.iter().collect::<Vec<_>>()[..] else {
            return Err(FieldError::new(
                "orientation",
                format!("a pose goal has one target point; got {}", targets.len()),
            ));
        };
        let markers = crate::pmp::orientation::marker_names(point);
        let keys: Vec<&String> = std::iter::once(point).chain(&markers).collect();
        let ci = self
            .config_for(&keys, torso, "orientation")
            .map_err(|_| no_markers(point))?;
        let out = self.marker_targets(ci, point, at, orientation, q_full)?;
        Ok((out, (orientation, point.clone())))
    }

    /// The targets of a pose goal on config `ci`: `point` at `at` and its markers where
    /// `orientation` puts them, at the lever the description has at `q_full`.
    fn marker_targets(
        &self,
        ci: usize,
        point: &str,
        at: &[f64; 3],
        orientation: Orientation,
        q_full: &[f64],
    ) -> std::result::Result<BTreeMap<String, [f64; 3]>, FieldError> {
        let configs = self.configs();
        let c = &configs[ci];
        let q: Vec<f64> = c.index.iter().map(|&i| q_full[i]).collect();
        crate::tasks::planner::pose_targets(&c.twin, &q, point, *at, orientation)
            .map(|t| t.into_iter().collect())
            .map_err(|e| FieldError::new("orientation", e.to_string()))
    }

    /// Whether config `ci` carries `point`'s three markers.
    fn has_markers(&self, ci: usize, point: &str) -> bool {
        let configs = self.configs();
        let points = &configs[ci].twin.body.points;
        crate::pmp::orientation::marker_names(point)
            .iter()
            .all(|m| points.contains(m))
    }

    /// The point a single `target_mm` pulls in `c`: the chain's main effector (a schema may list
    /// it after other points), else the first effector's first point (the iCub's palm).
    fn hand_of(&self, c: &Config) -> String {
        let net = &c.twin.body;
        if let EngineBody::Chain(chain) = &self.body
            && let Some(main) = chain
                .main_effector()
                .filter(|m| net.points.iter().any(|p| p == m))
        {
            return main.to_string();
        }
        net.points[net.effectors[0].points[0]].clone()
    }

    /// Most relaxation steps a reach may take (its restarts and equilibrium included): the
    /// service sorts queries into light and heavy work by it before running them. A sampled
    /// motion longer than a reply may carry is refused here, before any work.
    pub fn reach_work(&self, req: &ReachRequest) -> std::result::Result<usize, FieldError> {
        let restarts = req.restarts.unwrap_or(DEFAULT_RESTARTS).min(MAX_RESTARTS);
        let sampled = req.trajectory == Some(true) || req.execute == Some(true);
        let steps = if sampled {
            Self::motion_steps(check_tau(req.tau_s)?, self.trajectory_rate_hz)?
        } else {
            4
        };
        let equilibrium = if req.orientation.is_some() {
            100
        } else {
            RelaxParams::default().equilibrium_steps
        };
        let per_try = steps + equilibrium;
        Ok(if sampled {
            per_try
        } else {
            per_try * (restarts + 1)
        })
    }

    /// Most relaxation steps an imagination may take: each chain set it may try, restarts
    /// and equilibrium included.
    pub fn imagine_work(&self, req: &ImagineRequest) -> usize {
        let restarts = req.restarts.unwrap_or(DEFAULT_RESTARTS).min(MAX_RESTARTS);
        let tries = 2 * self.configs().len();
        let equilibrium = if req.orientation.is_some() {
            100
        } else {
            RelaxParams::default().equilibrium_steps
        };
        tries * (restarts + 1) * (4 + equilibrium)
    }

    /// Relaxes config `ci` from the full posture `q_full`; the result over the full joints.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &self,
        ci: usize,
        targets: &BTreeMap<String, [f64; 3]>,
        q_full: &[f64],
        tau: f64,
        tolerance: f64,
        restarts: usize,
        sample_rate: Option<f64>,
        deadline: Option<Instant>,
        pose: bool,
    ) -> Result<RunResult> {
        let configs = self.configs();
        let c = &configs[ci];
        let net = &c.twin.body;
        let q0: Vec<f64> = c.index.iter().map(|&i| q_full[i]).collect();
        let points: Vec<String> = targets.keys().cloned().collect();
        let goal = Goal {
            targets: targets.values().copied().collect(),
        };
        let t0 = std::time::Instant::now();
        let (q, reached, residual, verdict, steps, used, traj) = match sample_rate {
            None => {
                let params = BatchParams {
                    relax: self.relax_params(tau, tolerance, 4, deadline, pose),
                    points: points.clone(),
                    stiffness: Stiffness::Isotropic(1.0),
                    joint_field: JointField::default(),
                    restarts: c.restarts[..restarts].to_vec(),
                };
                let r = reach_all(net, std::slice::from_ref(&goal), &q0, &params)?
                    .pop()
                    .expect("one goal, one result");
                (
                    r.q,
                    r.reached,
                    r.residual_mm,
                    r.verdict,
                    r.steps,
                    r.restarts,
                    None,
                )
            }
            Some(rate) => {
                let steps = Self::motion_steps(tau, rate).map_err(|e| Error::Invalid(e.message))?;
                let params = self.relax_params(tau, tolerance, steps, deadline, pose);
                let attractors = points
                    .iter()
                    .zip(&goal.targets)
                    .map(|(p, t)| Attractor::new(net, p, *t, Stiffness::Isotropic(1.0)))
                    .collect::<Result<Vec<_>>>()?;
                let fields = Fields {
                    attractors,
                    joint: JointField::default(),
                };
                let mut relax = Relaxation::new(net);
                let mut tr = Trajectory::default();
                let s = relax.relax(&fields, &q0, &params, Some(&mut tr))?;
                let x = relax.points();
                let reached = points
                    .iter()
                    .flat_map(|p| {
                        let i = net.point_index(p).expect("point checked");
                        x[3 * i..3 * i + 3].to_vec()
                    })
                    .collect();
                (
                    relax.posture().to_vec(),
                    reached,
                    s.residual_mm,
                    s.verdict,
                    s.steps,
                    0,
                    Some(tr),
                )
            }
        };
        let time_us = t0.elapsed().as_secs_f64() * 1e6;
        let mut full = q_full.to_vec();
        for (&i, v) in c.index.iter().zip(&q) {
            full[i] = *v;
        }
        let pidx: Vec<usize> = points
            .iter()
            .map(|p| c.twin.truth.point_index(p))
            .collect::<Result<_>>()?;
        let truth = c.twin.true_positions(&q, &pidx)?;
        let triple = |v: &[f64], k: usize| [v[3 * k], v[3 * k + 1], v[3 * k + 2]];
        let predicted = points
            .iter()
            .enumerate()
            .map(|(k, p)| (p.clone(), triple(&reached, k)))
            .collect();
        let kinematics = points
            .iter()
            .enumerate()
            .map(|(k, p)| (p.clone(), triple(&truth, k)))
            .collect();
        let motion = traj.map(|tr| {
            let q_rad = (0..tr.len())
                .map(|i| {
                    let mut f = q_full.to_vec();
                    for (&j, v) in c.index.iter().zip(tr.q_at(i)) {
                        f[j] = *v;
                    }
                    f
                })
                .collect();
            TrajectoryReply {
                t_s: tr.t.clone(),
                q_rad,
            }
        });
        Ok(RunResult {
            q: full,
            predicted,
            kinematics,
            residual,
            verdict,
            steps,
            restarts: used,
            time_us,
            motion,
        })
    }

    /// Answers a reach; work past `deadline` is cut off with an error on the field `deadline`.
    pub fn reach(
        &self,
        req: &ReachRequest,
        deadline: Option<Instant>,
    ) -> std::result::Result<ReachOutcome, FieldError> {
        for (p, t) in &req.targets {
            check_target(&format!("targets.{p}"), t)?;
        }
        let tau = check_tau(req.tau_s)?;
        let pose = req.orientation.is_some();
        let tolerance = check_tolerance(req.tolerance_mm.or(pose.then_some(0.5)))?;
        let restarts = check_restarts(req.restarts)?;
        let (q0, source) = self.start(&req.start_rad)?;
        let (targets, orientation) = match &req.orientation {
            None => (req.targets.clone(), None),
            Some(o) => {
                let (t, o) = self.pose_targets(&req.targets, o, &q0, req.torso.unwrap_or(true))?;
                (t, Some(o))
            }
        };
        let keys: Vec<&String> = targets.keys().collect();
        let ci = self.config_for(&keys, req.torso.unwrap_or(true), "targets")?;
        let sampled = req.trajectory == Some(true) || req.execute == Some(true);
        if sampled {
            Self::motion_steps(tau, self.trajectory_rate_hz)?;
        }
        let r = self
            .run(
                ci,
                &targets,
                &q0,
                tau,
                tolerance,
                restarts,
                sampled.then_some(self.trajectory_rate_hz),
                deadline,
                pose,
            )
            .map_err(run_error)?;
        let orientation_error_deg =
            orientation.map(|(o, point): (Orientation, String)| orientation_error(o, &point, &r));
        let reply = ReachReply {
            verdict: verdict_name(r.verdict),
            residual_mm: r.residual,
            joints: self.joints.clone(),
            q_rad: r.q,
            predicted_mm: r.predicted,
            kinematics_mm: r.kinematics,
            steps: r.steps,
            restarts: r.restarts,
            start: source,
            time_us: r.time_us,
            trajectory: if req.trajectory == Some(true) {
                r.motion.clone()
            } else {
                None
            },
            motion: None,
            orientation_error_deg,
        };
        Ok(ReachOutcome {
            reply,
            motion: r.motion,
        })
    }

    /// Answers an imagination; work past `deadline` is cut off as for [`Engine::reach`].
    pub fn imagine(
        &self,
        req: &ImagineRequest,
        deadline: Option<Instant>,
    ) -> std::result::Result<ImagineReply, FieldError> {
        let configs = self.configs();
        let tau = check_tau(req.tau_s)?;
        let pose = req.orientation.is_some();
        let tolerance = check_tolerance(req.tolerance_mm.or(pose.then_some(0.5)))?;
        let restarts = check_restarts(req.restarts)?;
        let (q0, source) = self.start(&req.start_rad)?;
        let orientation = req
            .orientation
            .as_ref()
            .map(OrientationRequest::orientation)
            .transpose()?;
        // (config, goal) to try, cheapest first; a pose goal's markers are added per config below.
        let mut tries: Vec<(usize, BTreeMap<String, [f64; 3]>)> = Vec::new();
        match (&req.target_mm, &req.targets) {
            (Some(t), None) => {
                check_target("target_mm", t)?;
                for torso in [false, true] {
                    for (i, c) in configs.iter().enumerate() {
                        if c.torso == torso && c.twin.body.effectors.len() == 1 {
                            let name = self.hand_of(c);
                            if !pose || self.has_markers(i, &name) {
                                tries.push((i, BTreeMap::from([(name, *t)])));
                            }
                        }
                    }
                }
                if tries.is_empty() {
                    return Err(FieldError::new(
                        "orientation",
                        "no hand of the body has markers: serve it with --pose-goals",
                    ));
                }
            }
            (None, Some(targets)) => {
                for (p, t) in targets {
                    check_target(&format!("targets.{p}"), t)?;
                }
                let keys: Vec<&String> = targets.keys().collect();
                if pose && targets.len() != 1 {
                    return Err(FieldError::new(
                        "orientation",
                        format!("a pose goal has one target point; got {}", targets.len()),
                    ));
                }
                for torso in [false, true] {
                    // An unknown point is named as such before any marker is looked for.
                    let plain = self.config_for(&keys, torso, "targets")?;
                    let ci = if pose {
                        let point = keys[0];
                        let markers = crate::pmp::orientation::marker_names(point);
                        let with: Vec<&String> = std::iter::once(point).chain(&markers).collect();
                        self.config_for(&with, torso, "orientation")
                            .map_err(|_| no_markers(point))?
                    } else {
                        plain
                    };
                    if !tries.iter().any(|(c, _)| *c == ci) {
                        tries.push((ci, targets.clone()));
                    }
                }
            }
            _ => {
                return Err(FieldError::new(
                    "target_mm",
                    "give either target_mm (one hand, any chain) or targets (a goal per point)",
                ));
            }
        }
        // Each (config, goal) is a means for the planner, imagined all; the plan is its choice.
        let means = tries
            .iter()
            .map(|(ci, hand)| {
                let c = &configs[*ci];
                ReachOption {
                    label: *ci,
                    twin: c.twin.clone(),
                    points: hand.keys().cloned().collect(),
                    grip: None,
                    tool: None,
                    hands: hand
                        .keys()
                        .map(|p| (p.clone(), self.trusted_for(p)))
                        .collect(),
                    restarts: c.restarts.clone(),
                }
            })
            .collect();
        let goal: Vec<[f64; 3]> = tries[0].1.values().copied().collect();
        let planner = ReachPlanner::new(self.joints.clone(), self.default_start.clone(), means)
            .map_err(run_error)?;
        let params = PlanParams {
            start: Some(q0.clone()),
            restarts,
            relax: self.relax_params(tau, tolerance, 4, deadline, pose),
            imagine_all: true,
            orientation,
            // A target outside the learnt volume is reported, reached or not.
            trust: Trust::Goals,
        };
        let plan = planner.imagine(&goal, &params).map_err(run_error)?;
        let options = tries
            .into_iter()
            .zip(plan.tried)
            .map(|((ci, hand), m)| {
                let c = &configs[ci];
                let mut q = q0.clone();
                for (&i, v) in c.index.iter().zip(&m.q) {
                    q[i] = *v;
                }
                let orientation_error_deg = match orientation {
                    Some(o) => {
                        let point = hand.keys().next().expect("one target at least");
                        Some(hand_error(&c.twin, o, point, &m.q).map_err(run_error)?)
                    }
                    None => None,
                };
                Ok(ImaginedOption {
                    chains: c.chains.clone(),
                    targets: hand,
                    verdict: verdict_name(m.verdict),
                    residual_mm: m.residual_mm,
                    within_schema: m.within_schema,
                    q_rad: q,
                    restarts: m.restarts,
                    time_us: m.time_us,
                    orientation_error_deg,
                })
            })
            .collect::<std::result::Result<Vec<_>, FieldError>>()?;
        let plan = plan.chosen;
        Ok(ImagineReply {
            reachable: plan.is_some(),
            plan,
            joints: self.joints.clone(),
            options,
            start: source,
        })
    }

    /// Answers an fk query: every point's position (mm) at `q_rad`, or at the current posture,
    /// by the kinematic description and, with a learnt schema, by the schema.
    pub fn fk(&self, req: &FkRequest) -> std::result::Result<FkReply, FieldError> {
        let configs = self.configs();
        let q = match &req.q_rad {
            Some(q) => {
                self.check_full("q_rad", q)?;
                q.clone()
            }
            None => self.current(),
        };
        let c = &configs[self.full];
        let err = |e: Error| FieldError::new("q_rad", e.to_string());
        let qn: Vec<f64> = c.index.iter().map(|&i| q[i]).collect();
        let named = |net: &crate::pmp::PmpNetwork| -> Result<BTreeMap<String, [f64; 3]>> {
            let mut ws = net.workspace();
            net.positions(&mut ws, &qn)?;
            Ok(net
                .points
                .iter()
                .enumerate()
                .map(|(k, p)| (p.clone(), [ws.x[3 * k], ws.x[3 * k + 1], ws.x[3 * k + 2]]))
                .collect())
        };
        Ok(FkReply {
            joints: self.joints.clone(),
            kinematics_mm: named(&c.twin.truth).map_err(err)?,
            schema_mm: if self.learnt {
                named(&c.twin.body).map_err(err)?
            } else {
                BTreeMap::new()
            },
            q_rad: q,
        })
    }

    /// Answers an info query; `prefix` is the key expressions' prefix the service runs under.
    pub fn info(&self, prefix: &str) -> InfoReply {
        let configs = self.configs();
        let full = &configs[self.full].twin.body;
        let st = self.stats.lock().expect("stats lock");
        InfoReply {
            robot: self.robot.clone(),
            prefix: prefix.to_string(),
            body: if self.learnt { "schema" } else { "exact" }.into(),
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
                .segments
                .iter()
                .map(|s| ChainInfo {
                    name: s.name.clone(),
                    joints: s.joints.clone(),
                })
                .collect(),
            points: full.points.clone(),
            default_start_rad: self.default_start.clone(),
            current_rad: self.current(),
            schema: self.schema.clone(),
            trajectory_rate_hz: self.trajectory_rate_hz,
            joint_states_received: st.received,
            joint_states_rejected: st.rejected,
            last_joint_states_error: st.last_error.clone(),
            version: env!("CARGO_PKG_VERSION").into(),
            queries: None,
        }
    }
}

struct RunResult {
    q: Vec<f64>,
    predicted: BTreeMap<String, [f64; 3]>,
    kinematics: BTreeMap<String, [f64; 3]>,
    residual: f64,
    verdict: Verdict,
    steps: usize,
    restarts: usize,
    time_us: f64,
    motion: Option<TrajectoryReply>,
}

/// A relaxation's error as a reply's: a deadline names the field `deadline`.
/// The refusal of a pose goal on a point without markers.
fn no_markers(point: &str) -> FieldError {
    FieldError::new(
        "orientation",
        format!(
            "the body has no markers on '{point}' ({point}+x, +y, +z): serve it with --pose-goals"
        ),
    )
}

/// The angle (degrees) between the hand's orientation after a run, by its markers on the
/// kinematic description, and the goal's.
fn orientation_error(o: Orientation, point: &str, r: &RunResult) -> f64 {
    let at = |n: &str| r.kinematics.get(n).copied();
    let p = at(point).expect("the hand is a goal point");
    let m = crate::pmp::orientation::marker_names(point).map(|n| at(&n).unwrap_or(p));
    o.error(p, m).to_degrees()
}

/// [`orientation_error`] of an imagined posture `q` (the twin's joints), on the description.
fn hand_error(twin: &Twin, o: Orientation, point: &str, q: &[f64]) -> Result<f64> {
    let hand = twin.truth.point_index(point)?;
    // A marker the body lacks is one the orientation does not use: it stands at the hand.
    let idx: Vec<usize> = std::iter::once(hand)
        .chain(
            crate::pmp::orientation::marker_names(point)
                .iter()
                .map(|m| twin.truth.point_index(m).unwrap_or(hand)),
        )
        .collect();
    let x = twin.true_positions(q, &idx)?;
    let at = |k: usize| [x[3 * k], x[3 * k + 1], x[3 * k + 2]];
    Ok(o.error(at(0), [at(1), at(2), at(3)]).to_degrees())
}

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
