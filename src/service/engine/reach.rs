//! Reach and imagine requests: which body moves toward which goals, relaxed as the request
//! says; the reaching itself is the front door's ([`Body::reach_points_tuned`],
//! [`Body::record_points_tuned`], and for a pose goal [`Body::reach_pose_tuned`],
//! [`Body::record_pose_tuned`]).

use std::collections::BTreeMap;
use std::time::Instant;

use super::{Config, Engine, ReachOutcome, run_error, verdict_name};
use crate::body::{
    Motion, Orientation, PointGoals, PointsReach, PoseGoal, PoseReach, RelaxParams, Tuning,
};
use crate::service::protocol::*;

type Reply<T> = std::result::Result<T, FieldError>;

/// Targets by point (mm).
type Targets = BTreeMap<String, [f64; 3]>;

/// Equilibrium substeps of a relaxation: turning the hand far takes more than moving it.
fn equilibrium_steps(pose: bool) -> usize {
    if pose {
        100
    } else {
        RelaxParams::default().equilibrium_steps
    }
}

/// A request's relaxation settings, checked, as the front door takes them.
struct Asked {
    tuning: Tuning,
    orientation: Option<Orientation>,
}

/// What a request asks of the relaxation.
struct Relaxing<'r> {
    tau_s: Option<f64>,
    tolerance_mm: Option<f64>,
    tolerance_deg: Option<f64>,
    restarts: Option<usize>,
    orientation: Option<&'r OrientationRequest>,
}

/// A request that relaxes the body.
trait Relaxes {
    fn relaxing(&self) -> Relaxing<'_>;
}

/// Reach and imagine requests carry the same relaxation fields.
macro_rules! relaxes {
    ($($request:ty),*) => {$(
        impl Relaxes for $request {
            fn relaxing(&self) -> Relaxing<'_> {
                Relaxing {
                    tau_s: self.tau_s,
                    tolerance_mm: self.tolerance_mm,
                    tolerance_deg: self.tolerance_deg,
                    restarts: self.restarts,
                    orientation: self.orientation.as_ref(),
                }
            }
        }
    )*};
}

relaxes!(ReachRequest, ImagineRequest);

impl Asked {
    /// A request's `tau_s`, `tolerance_mm`, `tolerance_deg`, `restarts` and `orientation`,
    /// checked; 4 motion steps, cut off at `deadline`. A pose goal's tolerances are its pose
    /// tolerance: the polish's, not the relaxation's.
    fn of(r: Relaxing<'_>, deadline: Option<Instant>) -> Reply<Asked> {
        let tau = check_tau(r.tau_s)?;
        let pose = r.orientation.is_some();
        let (tolerance_mm, pose_tolerance) = if pose {
            let t = check_pose_tolerance(r.tolerance_mm, r.tolerance_deg)?;
            (None, Some(t))
        } else if r.tolerance_deg.is_some() {
            return Err(FieldError::new(
                "tolerance_deg",
                "an orientation's tolerance is for a pose goal: give orientation",
            ));
        } else {
            (Some(check_tolerance(r.tolerance_mm)?), None)
        };
        let restarts = check_restarts(r.restarts)?;
        let orientation = r
            .orientation
            .map(OrientationRequest::orientation)
            .transpose()?;
        Ok(Asked {
            tuning: Tuning {
                tau_s: Some(tau),
                steps: Some(4),
                tolerance_mm,
                equilibrium_steps: Some(equilibrium_steps(pose)),
                restarts: Some(restarts),
                deadline,
                pose_tolerance,
            },
            orientation,
        })
    }
}

/// The refusal of a pose goal on a point without markers.
fn no_markers(point: &str) -> FieldError {
    FieldError::new(
        "orientation",
        format!(
            "the body has no markers on '{point}' ({point}+x, +y, +z): serve it with --pose-goals"
        ),
    )
}

/// The one target of a pose goal.
fn pose_target(targets: &Targets) -> Reply<(&String, &[f64; 3])> {
    match targets.iter().collect::<Vec<_>>()[..] {
        [one] => Ok(one),
        _ => Err(FieldError::new(
            "orientation",
            format!("a pose goal has one target point; got {}", targets.len()),
        )),
    }
}

/// Of the configs that `fits`, the one with the fewest points, torso as asked where any has it.
fn pick(configs: &[Config], torso: bool, fits: impl Fn(&Config) -> bool) -> Option<usize> {
    let any_torso = configs.iter().any(|d| d.torso == torso);
    let points = |c: &Config| c.body.point_names().len();
    (0..configs.len())
        .filter(|&i| (configs[i].torso == torso || !any_torso) && fits(&configs[i]))
        .min_by_key(|&i| points(&configs[i]))
}

/// The config whose points cover `keys` with the fewest points, torso as asked; `field` names
/// an unknown point.
fn config_for(configs: &[Config], keys: &[&String], torso: bool, field: &str) -> Reply<usize> {
    if keys.is_empty() {
        return Err(FieldError::new(field, "no target given"));
    }
    let has = |c: &Config, k: &str| c.body.point_names().contains(&k);
    pick(configs, torso, |c| keys.iter().all(|k| has(c, k))).ok_or_else(|| {
        let known = configs[configs.len() - 1].body.point_names();
        let bad = keys
            .iter()
            .find(|k| !known.contains(&k.as_str()))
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

/// The config that turns `point` by its markers, torso as asked.
fn pose_config(configs: &[Config], point: &str, torso: bool) -> Reply<usize> {
    pick(configs, torso, |c| c.body.pose_hand() == Some(point)).ok_or_else(|| no_markers(point))
}

/// A request's goal on config `c`: the points it pulls (for a pose goal, the hand and the
/// markers its orientation turns), and the pose goal itself.
struct Goals {
    points: PointGoals,
    pose: Option<PoseGoal>,
}

/// The goals of `targets` (mm) on config `c`: the targets as they are, or a pose goal's hand
/// and the markers `orientation` turns.
fn goals_on(c: &Config, targets: &Targets, orientation: Option<Orientation>) -> Reply<Goals> {
    let (points, pose) = match orientation {
        None => {
            let points: Vec<&str> = targets.keys().map(String::as_str).collect();
            let rows = vec![targets.values().copied().collect()];
            (PointGoals::mm(&points, rows), None)
        }
        Some(orientation) => {
            let (_, at) = pose_target(targets)?;
            let pose = PoseGoal {
                position_m: at.map(|v| v * 1e-3),
                orientation,
            };
            (c.body.pose_point_goals(&pose), Some(pose))
        }
    };
    let points = points.map_err(|e| FieldError::new("orientation", e.to_string()))?;
    Ok(Goals { points, pose })
}

/// A reach's outcome as a reply gives it: its pulled points' reach, and for a pose goal how far
/// the description's hand is turned from its orientation (deg).
type Reached = (PointsReach, Option<f64>);

/// The goal reached on config `c` from `q` (its joints), as `tuning` says; recorded, with its
/// motion, when `recorded`. A pose goal ends polished to the tuning's pose tolerance.
fn reach_on(
    c: &Config,
    goals: &Goals,
    q: &[f64],
    tuning: &Tuning,
    recorded: bool,
) -> Reply<(Reached, Option<Motion>)> {
    let body = &c.body;
    match (&goals.pose, recorded) {
        (None, false) => {
            let r = body.reach_points_tuned(&goals.points, q, tuning);
            let r = r.map_err(run_error)?.into_iter().next();
            Ok(((r.expect("one goal, one result"), None), None))
        }
        (None, true) => {
            let (r, m) = body
                .record_points_tuned(&goals.points, 0, q, tuning)
                .map_err(run_error)?;
            Ok(((r, None), Some(m)))
        }
        (Some(g), false) => {
            let r = body.reach_pose_tuned(std::slice::from_ref(g), q, tuning);
            let r = r.map_err(run_error)?.into_iter().next();
            Ok((
                pulled(c, &goals.points, r.expect("one goal, one result"))?,
                None,
            ))
        }
        (Some(g), true) => {
            let (r, m) = body.record_pose_tuned(g, q, tuning).map_err(run_error)?;
            Ok((pulled(c, &goals.points, r)?, Some(m)))
        }
    }
}

/// A pose reach as the reach of the points it pulled (the hand and its markers), measured at
/// its posture by the body model and by the description.
fn pulled(c: &Config, points: &PointGoals, p: PoseReach) -> Reply<Reached> {
    let names = c.body.point_names();
    let index = points
        .points()
        .iter()
        .map(|g| {
            let k = names.iter().position(|n| n == g);
            k.ok_or_else(|| FieldError::new("orientation", format!("no point '{g}' on the body")))
        })
        .collect::<Reply<Vec<_>>>()?;
    let at = |all: Vec<[f64; 3]>| index.iter().map(|&k| all[k]).collect::<Vec<_>>();
    let q = p.reach.q;
    let reach = PointsReach {
        points_m: at(c.body.fk(&q).map_err(run_error)?),
        true_points_m: at(c.body.true_fk(&q).map_err(run_error)?),
        residual_m: p.reach.residual_m,
        verdict: p.reach.verdict,
        restarts: p.reach.restarts,
        steps: p.reach.steps,
        start: p.reach.start,
        time_s: p.time_s,
        sureness: p.reach.sureness,
        q,
    };
    Ok((reach, Some(p.true_orientation_error_rad.to_degrees())))
}

/// Each goal point's position (mm), by name.
fn named_mm(goals: &PointGoals, x: &[[f64; 3]]) -> Targets {
    goals
        .points()
        .iter()
        .cloned()
        .zip(x.iter().map(|p| p.map(|v| v * 1e3)))
        .collect()
}

impl Engine {
    /// Answers a reach; work past `deadline` is cut off with an error on the field `deadline`.
    pub fn reach(&self, req: &ReachRequest, deadline: Option<Instant>) -> Reply<ReachOutcome> {
        for (p, t) in &req.targets {
            check_target(&format!("targets.{p}"), t)?;
        }
        let mut asked = Asked::of(req.relaxing(), deadline)?;
        let (q0, source) = self.start(&req.start_rad)?;
        let configs = self.bodies();
        let torso = req.torso.unwrap_or(true);
        let ci = match asked.orientation {
            None => {
                let keys: Vec<&String> = req.targets.keys().collect();
                config_for(&configs, &keys, torso, "targets")?
            }
            Some(_) => {
                let (point, _) = pose_target(&req.targets)?;
                pose_config(&configs, point, torso)?
            }
        };
        let c = &configs[ci];
        let goals = goals_on(c, &req.targets, asked.orientation)?;
        let sampled = req.trajectory == Some(true) || req.execute == Some(true);
        if sampled {
            let tau = asked.tuning.tau_s.expect("checked");
            asked.tuning.steps = Some(Self::motion_steps(tau, self.trajectory_rate_hz)?);
        }
        let q = c.local(&q0);
        let t0 = Instant::now();
        let ((r, orientation_error_deg), m) = reach_on(c, &goals, &q, &asked.tuning, sampled)?;
        let motion = m.map(|m| {
            let q_rad = (0..m.len()).map(|i| c.global(&q0, m.q_at(i))).collect();
            TrajectoryReply { t_s: m.t_s, q_rad }
        });
        let time_us = t0.elapsed().as_secs_f64() * 1e6;
        let goals = &goals.points;
        let reply = ReachReply {
            verdict: verdict_name(r.verdict),
            residual_mm: r.residual_m * 1e3,
            joints: self.joints.clone(),
            q_rad: c.global(&q0, &r.q),
            predicted_mm: named_mm(goals, &r.points_m),
            kinematics_mm: named_mm(goals, &r.true_points_m),
            steps: r.steps,
            restarts: r.restarts,
            start: source,
            time_us,
            trajectory: if req.trajectory == Some(true) {
                motion.clone()
            } else {
                None
            },
            motion: None,
            orientation_error_deg,
            expected_error: r.sureness.as_ref().map(ExpectedError::from),
            observed: self.agreement(),
            schema_version: self.version().map(|v| v.seq),
        };
        Ok(ReachOutcome { reply, motion })
    }

    /// The (config, targets) an imagination tries, cheapest first: with `target_mm`, each
    /// single hand (with markers for a pose goal), the torso frozen then recruited; with
    /// `targets`, the config that has their points, the torso frozen then recruited.
    fn tries(
        &self,
        configs: &[Config],
        req: &ImagineRequest,
        pose: bool,
    ) -> Reply<Vec<(usize, Targets)>> {
        let mut tries: Vec<(usize, Targets)> = Vec::new();
        match (&req.target_mm, &req.targets) {
            (Some(t), None) => {
                check_target("target_mm", t)?;
                for torso in [false, true] {
                    for (i, c) in configs.iter().enumerate() {
                        let hands = c.body.goal_points();
                        if c.torso == torso && hands.len() == 1 {
                            let name = hands[0];
                            if !pose || c.body.pose_hand() == Some(name) {
                                tries.push((i, BTreeMap::from([(name.to_string(), *t)])));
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
                if pose {
                    pose_target(targets)?;
                }
                for torso in [false, true] {
                    // An unknown point is named as such before any marker is looked for.
                    let plain = config_for(configs, &keys, torso, "targets")?;
                    let ci = if pose {
                        pose_config(configs, keys[0], torso)?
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
        Ok(tries)
    }

    /// Answers an imagination: every way of reaching the goal is imagined, and the plan is the
    /// first that reaches it where its body model is trusted. Work past `deadline` is cut off
    /// as for [`Engine::reach`].
    pub fn imagine(&self, req: &ImagineRequest, deadline: Option<Instant>) -> Reply<ImagineReply> {
        let configs = self.bodies();
        let asked = Asked::of(req.relaxing(), deadline)?;
        let (q0, source) = self.start(&req.start_rad)?;
        let tries = self.tries(&configs, req, asked.orientation.is_some())?;
        let options = tries
            .into_iter()
            .map(|(ci, targets)| {
                let c = &configs[ci];
                let goals = goals_on(c, &targets, asked.orientation)?;
                let q = c.local(&q0);
                let ((r, orientation_error_deg), _) =
                    reach_on(c, &goals, &q, &asked.tuning, false)?;
                Ok(ImaginedOption {
                    chains: c.chains.clone(),
                    targets,
                    verdict: verdict_name(r.verdict),
                    residual_mm: r.residual_m * 1e3,
                    // A target outside the learnt volume is reported, reached or not.
                    within_schema: c.body.goal_trusted(&goals.points, 0),
                    q_rad: c.global(&q0, &r.q),
                    restarts: r.restarts,
                    time_us: r.time_s * 1e6,
                    orientation_error_deg,
                    expected_error: r.sureness.as_ref().map(ExpectedError::from),
                })
            })
            .collect::<Reply<Vec<_>>>()?;
        let plan = options
            .iter()
            .position(|o| o.verdict == VerdictName::Reached && o.within_schema);
        Ok(ImagineReply {
            reachable: plan.is_some(),
            plan,
            joints: self.joints.clone(),
            options,
            start: source,
        })
    }

    /// Samples of a motion of `tau` s at `rate` Hz, refused beyond what one motion may carry.
    fn motion_steps(tau: f64, rate: f64) -> Reply<usize> {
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

    /// Most relaxation steps a reach may take (its restarts and equilibrium included): the
    /// service sorts queries into light and heavy work by it before running them. A sampled
    /// motion longer than a reply may carry is refused here, before any work.
    pub fn reach_work(&self, req: &ReachRequest) -> Reply<usize> {
        let restarts = req.restarts.unwrap_or(DEFAULT_RESTARTS).min(MAX_RESTARTS);
        let sampled = req.trajectory == Some(true) || req.execute == Some(true);
        let steps = if sampled {
            Self::motion_steps(check_tau(req.tau_s)?, self.trajectory_rate_hz)?
        } else {
            4
        };
        let per_try = steps + equilibrium_steps(req.orientation.is_some());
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
        let tries = 2 * self.bodies().len();
        tries * (restarts + 1) * (4 + equilibrium_steps(req.orientation.is_some()))
    }
}
