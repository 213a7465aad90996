//! Choosing how to reach (SPEC §6, imagination): a goal is imagined with each means in turn,
//! cheapest first, and the first that reaches it in the body schema, with every hand inside the
//! volume its schema was learnt in, is chosen. Nothing moves: the plan says which means to use,
//! or that none reaches the goal.
//!
//! [`ReachPlanner`] is that policy for any body: a list of [`ReachOption`]s (a label, a network
//! and its exact twin, the goal's points, the hands and their trusted boxes, an optional grip or
//! tool), imagined with one [`PlanParams`]. [`ReachPlanner::icub`] builds the iCub's means: the
//! right arm, the left arm (the torso frozen), each arm with the torso recruited, then a stick
//! held in both hands. The service's `imagine` builds its options per query (its chains).

use std::sync::Arc;

use super::geometry::{P3, dist};
use super::known::{self, Box6};
use crate::body::Body;
use crate::error::{Error, Result};
use crate::kinematics::Model;
use crate::pmp::orientation::{self, Orientation};
use crate::pmp::preset::{Arms, Knowledge, Twin};
use crate::pmp::tool::{self, RigidTool};
use crate::pmp::*;
use crate::schema::Schema;

/// One way of reaching.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Means {
    /// One arm's palm, the torso frozen or recruited.
    Arm {
        /// Which arm: right or left.
        arm: Arms,
        /// Whether the torso is recruited.
        torso: bool,
    },
    /// The tip of a stick held in both hands (the torso recruited).
    Stick {
        /// How far past the right palm the stick's tip lies (mm).
        beyond_mm: f64,
    },
}

impl Means {
    /// A short label of the means, e.g. `right arm + torso`.
    pub fn describe(&self) -> String {
        match self {
            Means::Arm { arm, torso } => format!(
                "{} arm{}",
                match arm {
                    Arms::Right => "right",
                    Arms::Left => "left",
                    Arms::Both => "both",
                },
                if *torso { " + torso" } else { "" }
            ),
            Means::Stick { beyond_mm } => format!("stick ({beyond_mm:.0} mm past the right palm)"),
        }
    }
}

/// Most imagined restarts one plan may ask of each means (each is a relaxation).
pub const MAX_PLAN_RESTARTS: usize = 10_000;

/// Where a means' hands must lie for its imagination to be trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Trust {
    /// Where imagination leaves each hand.
    #[default]
    Hands,
    /// Where the goal puts each hand that is a goal point (its target and its markers'); a hand
    /// that is not (one holding a tool) where imagination leaves it. This also says, for a means
    /// that does not reach, whether the goal asked the schema to extrapolate.
    Goals,
}

/// One means of reaching, as the planner imagines it.
#[derive(Debug, Clone)]
pub struct ReachOption<L> {
    /// What the plan calls it (e.g. a [`Means`]).
    pub label: L,
    /// The network imagined through (a schema or the exact body) and its exact twin; shared, so
    /// an option per query costs no network.
    pub twin: Arc<Twin>,
    /// The goal's points, one per goal position, in that order.
    pub points: Vec<String>,
    /// The target (mm) of the network's point `grip`, held while reaching (a tool in two hands).
    pub grip: Option<P3>,
    /// The tool whose tip is the goal point and the network points holding it, for
    /// [`ReachPlanner::executed`].
    pub tool: Option<(RigidTool, [String; 2])>,
    /// The hands (network points) and the box (mm) each must lie in; `None`: trusted everywhere.
    pub hands: Vec<(String, Option<Box6>)>,
    /// Imagined restart postures (network joints), seeded; a plan uses the first
    /// [`PlanParams::restarts`].
    pub restarts: Arc<[Vec<f64>]>,
}

/// The per-plan settings: where to start, how to relax, when to stop, what to judge.
#[derive(Debug, Clone)]
pub struct PlanParams {
    /// The body's posture to start from (rad, [`ReachPlanner::joints`] order); each means starts
    /// from its joints' values. `None`: the planner's default start.
    pub start: Option<Vec<f64>>,
    /// Imagined restarts per means while its goal is not reached.
    pub restarts: usize,
    /// The relaxation: time base, steps, tolerances, deadline.
    pub relax: RelaxParams,
    /// Imagine every means, not only up to the first accepted (the plan is the same).
    pub imagine_all: bool,
    /// A pose goal: the hand (the goal's one point) also turned this way, by its three markers.
    pub orientation: Option<Orientation>,
    /// What must lie inside the learnt volume.
    pub trust: Trust,
}

impl Default for PlanParams {
    fn default() -> Self {
        PlanParams {
            start: None,
            restarts: 10,
            relax: RelaxParams::default(),
            imagine_all: false,
            orientation: None,
            trust: Trust::Hands,
        }
    }
}

impl PlanParams {
    /// Refuses a bad relaxation, too many restarts or a non-finite start, naming the field.
    pub fn validate(&self) -> Result<()> {
        self.relax.validate()?;
        if self.restarts > MAX_PLAN_RESTARTS {
            return Err(Error::Invalid(format!(
                "plan: restarts = {} is more than the {MAX_PLAN_RESTARTS} allowed",
                self.restarts
            )));
        }
        if let Some(i) = self
            .start
            .as_ref()
            .and_then(|q| q.iter().position(|v| !v.is_finite()))
        {
            return Err(Error::Invalid(format!(
                "plan: start[{i}] must be a finite angle (rad)"
            )));
        }
        Ok(())
    }
}

/// What imagination found for one means.
#[derive(Debug, Clone, PartialEq)]
pub struct MeansOutcome<L = Means> {
    /// The means imagined.
    pub means: L,
    /// Whether the body schema reached the goal with it.
    pub verdict: Verdict,
    /// The largest goal residual in the body schema (mm).
    pub residual_mm: f64,
    /// Every hand lies inside the volume its schema was learnt in ([`PlanParams::trust`]).
    pub within_schema: bool,
    /// The imagined final posture, in `joints` order.
    pub q: Vec<f64>,
    /// The network's joints, the order of `q`.
    pub joints: Vec<String>,
    /// Imagined restarts run after the relaxation from the start (0: none was needed).
    pub restarts: usize,
    /// Wall time of this means' imagination, restarts included (µs).
    pub time_us: f64,
}

impl<L> MeansOutcome<L> {
    /// Whether the means reaches the goal with every hand inside its learnt volume.
    pub fn accepted(&self) -> bool {
        self.verdict == Verdict::Reached && self.within_schema
    }
}

/// The means tried (in order, up to the chosen one or all of them) and the choice.
#[derive(Debug, Clone, PartialEq)]
pub struct ReachPlan<L = Means> {
    /// The outcomes, cheapest means first.
    pub tried: Vec<MeansOutcome<L>>,
    /// Index into `tried` of the first accepted; `None`: no means reaches the goal.
    pub chosen: Option<usize>,
}

/// An option and where its joints, goal points and hands are.
#[derive(Debug)]
struct Placed<L> {
    option: ReachOption<L>,
    /// Each network joint's place in the body's posture.
    index: Vec<usize>,
    /// The hands' network points and, for a hand that is a goal point, its place in the goal.
    hands: Vec<(usize, Option<usize>, Option<Box6>)>,
}

/// Means of reaching, cheapest first, each a network (schema or exact) with its exact twin.
#[derive(Debug)]
pub struct ReachPlanner<L = Means> {
    joints: Vec<String>,
    start: Vec<f64>,
    options: Vec<Placed<L>>,
}

/// A pose goal's targets on `twin` at posture `q` (its joints): `point` at `at`, then its markers
/// where `orientation` puts them, at the lever (hand to its x marker) the exact twin has at `q`.
pub fn pose_targets(
    twin: &Twin,
    q: &[f64],
    point: &str,
    at: P3,
    orientation: Orientation,
) -> Result<Vec<(String, P3)>> {
    let markers = orientation::marker_names(point);
    let truth = &twin.truth;
    let ip = truth.point_index(point)?;
    let ix = truth.point_index(&markers[0])?;
    let x = twin.true_positions(q, &[ip, ix])?;
    let lever = ((x[3] - x[0]).powi(2) + (x[4] - x[1]).powi(2) + (x[5] - x[2]).powi(2)).sqrt();
    let mut out = vec![(point.to_string(), at)];
    for (a, d) in orientation.marker_offsets(lever) {
        out.push((markers[a].clone(), [at[0] + d.x, at[1] + d.y, at[2] + d.z]));
    }
    Ok(out)
}

impl ReachPlanner<Means> {
    /// The iCub's arms (and, with `stick`, a stick `beyond_mm` long past the right palm, its map
    /// learnt by practice on the true body) through `knowledge`.
    pub fn icub(
        model: &Arc<Model>,
        knowledge: &Knowledge,
        stick: Option<f64>,
        seed: u64,
    ) -> Result<ReachPlanner> {
        let arms = model.two_arms()?;
        let (right_hand, left_hand) = (arms.right.hand(), arms.left.hand());
        // Each means' body as the front door builds it: its networks, start posture, learnt
        // volume per hand, and restarts seeded per means.
        let mk = |arms, torso, seed| {
            Body::of_model(model)
                .arms(arms, torso)
                .knowledge(knowledge)
                .restarts(10)
                .seed(seed)
                .build()
        };
        let mut options = Vec::new();
        let mut starts = Vec::new();
        for torso in [false, true] {
            for (arm, point) in [(Arms::Right, right_hand), (Arms::Left, left_hand)] {
                let body = mk(arm, torso, seed + options.len() as u64)?;
                options.push(ReachOption {
                    label: Means::Arm { arm, torso },
                    restarts: body.restart_postures().to_vec().into(),
                    points: vec![point.into()],
                    grip: None,
                    tool: None,
                    hands: vec![(point.into(), body.trusted_boxes_mm()[0].1)],
                    twin: Arc::new(body.twin().clone()),
                });
                starts.push(body.start().to_vec());
            }
        }
        if let Some(beyond_mm) = stick {
            if !(beyond_mm.is_finite() && beyond_mm > 0.0) {
                return Err(Error::Invalid(format!(
                    "stick length {beyond_mm} mm must be positive"
                )));
            }
            let t = RigidTool::Stick { beyond_mm };
            let body = mk(Arms::Both, true, seed + 9)?;
            let mut twin = body.twin().clone();
            let start = body.start();
            let map: Schema = tool::learn_on(t, &twin.truth, start, seed, arms)?;
            let grip = tool::attach(&mut twin, t, &map, start, arms)?;
            let held = t.held_at(arms)?.map(String::from);
            let hands = body
                .trusted_boxes_mm()
                .into_iter()
                .map(|(p, b)| (p.to_string(), b))
                .collect();
            options.push(ReachOption {
                label: Means::Stick { beyond_mm },
                restarts: body.restart_postures().to_vec().into(),
                points: vec![t.tip_point()],
                grip,
                tool: Some((t, held)),
                hands,
                twin: Arc::new(twin),
            });
            starts.push(start.to_vec());
        }
        // The body's joints, each as its first means has it, and where each means starts.
        let mut joints: Vec<String> = Vec::new();
        let mut start = Vec::new();
        for (o, q) in options.iter().zip(starts) {
            for (j, v) in o.twin.body.joints.iter().zip(q) {
                if !joints.contains(j) {
                    joints.push(j.clone());
                    start.push(v);
                }
            }
        }
        ReachPlanner::new(joints, start, options)
    }

    /// Imagines `goal` (mm, the iCub's root frame) with each means in turn until one is accepted.
    pub fn plan(&self, goal: P3) -> Result<ReachPlan> {
        self.imagine(&[goal], &PlanParams::default())
    }
}

impl<L: Clone + PartialEq> ReachPlanner<L> {
    /// A planner over a body with `joints` (the postures' order) and default `start` (rad),
    /// trying `options` in order. Refused: a means whose joints, goal points or hands its
    /// network lacks, or a start of the wrong length.
    pub fn new(
        joints: Vec<String>,
        start: Vec<f64>,
        options: Vec<ReachOption<L>>,
    ) -> Result<ReachPlanner<L>> {
        if start.len() != joints.len() {
            return Err(Error::Invalid(format!(
                "planner: the start has {} values; the body's joints are {}",
                start.len(),
                joints.len()
            )));
        }
        let options = options
            .into_iter()
            .enumerate()
            .map(|(k, option)| {
                let net = &option.twin.body;
                let index = net
                    .joints
                    .iter()
                    .map(|j| {
                        joints.iter().position(|b| b == j).ok_or_else(|| {
                            Error::Invalid(format!(
                                "planner: means {k}'s joint '{j}' is not one of the body's joints"
                            ))
                        })
                    })
                    .collect::<Result<Vec<_>>>()?;
                if option.points.is_empty() {
                    return Err(Error::Invalid(format!(
                        "planner: means {k} has no goal point"
                    )));
                }
                for p in &option.points {
                    net.point_index(p)?;
                }
                let hands = option
                    .hands
                    .iter()
                    .map(|(h, b)| {
                        Ok((
                            net.point_index(h)?,
                            option.points.iter().position(|p| p == h),
                            *b,
                        ))
                    })
                    .collect::<Result<Vec<_>>>()?;
                Ok(Placed {
                    option,
                    index,
                    hands,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(ReachPlanner {
            joints,
            start,
            options,
        })
    }

    /// The body's joints: the order of [`PlanParams::start`].
    pub fn joints(&self) -> &[String] {
        &self.joints
    }

    /// The means, in the order they are tried.
    pub fn means(&self) -> Vec<L> {
        self.options
            .iter()
            .map(|o| o.option.label.clone())
            .collect()
    }

    /// Imagines `goal` (mm, one position per goal point of every means) with each means in turn,
    /// until one is accepted or, with [`PlanParams::imagine_all`], through all of them.
    pub fn imagine(&self, goal: &[P3], params: &PlanParams) -> Result<ReachPlan<L>> {
        params.validate()?;
        if let Some(g) = goal.iter().find(|g| g.iter().any(|v| !v.is_finite())) {
            return Err(Error::Invalid(format!("goal {g:?} mm must be finite")));
        }
        let base = match &params.start {
            Some(q) if q.len() != self.joints.len() => {
                return Err(Error::Invalid(format!(
                    "plan: start has {} values; the body's joints are {} ({})",
                    q.len(),
                    self.joints.len(),
                    self.joints.join(", ")
                )));
            }
            Some(q) => q.as_slice(),
            None => self.start.as_slice(),
        };
        let mut tried = Vec::new();
        let mut chosen = None;
        for (k, o) in self.options.iter().enumerate() {
            let m = self.imagine_one(k, o, goal, base, params)?;
            if chosen.is_none() && m.accepted() {
                chosen = Some(tried.len());
            }
            tried.push(m);
            if chosen.is_some() && !params.imagine_all {
                break;
            }
        }
        Ok(ReachPlan { tried, chosen })
    }

    fn imagine_one(
        &self,
        k: usize,
        o: &Placed<L>,
        goal: &[P3],
        base: &[f64],
        params: &PlanParams,
    ) -> Result<MeansOutcome<L>> {
        let opt = &o.option;
        let net = &opt.twin.body;
        if opt.points.len() != goal.len() {
            return Err(Error::Invalid(format!(
                "goal: {} positions for means {k}'s {} points ({})",
                goal.len(),
                opt.points.len(),
                opt.points.join(", ")
            )));
        }
        let restarts = opt.restarts.get(..params.restarts).ok_or_else(|| {
            Error::Invalid(format!(
                "plan: restarts = {} but means {k} holds {} restart postures",
                params.restarts,
                opt.restarts.len()
            ))
        })?;
        let start: Vec<f64> = o.index.iter().map(|&i| base[i]).collect();
        // The goal's targets: its points', or a pose goal's hand and markers.
        let targets: Vec<(String, P3)> = match params.orientation {
            None => opt
                .points
                .iter()
                .cloned()
                .zip(goal.iter().copied())
                .collect(),
            Some(orientation) => {
                let [point] = &opt.points[..] else {
                    return Err(Error::Invalid(format!(
                        "orientation: a pose goal has one target point; means {k} has {}",
                        opt.points.len()
                    )));
                };
                pose_targets(&opt.twin, &start, point, goal[0], orientation)?
            }
        };
        let t0 = std::time::Instant::now();
        let mut attractors = targets
            .iter()
            .map(|(p, t)| Attractor::new(net, p, *t, Stiffness::Isotropic(1.0)))
            .collect::<Result<Vec<_>>>()?;
        if let Some(g) = opt.grip {
            attractors.push(Attractor::new(net, "grip", g, Stiffness::Isotropic(1.0))?);
        }
        let fields = Fields {
            attractors,
            joint: JointField::default(),
        };
        let mut r = Relaxation::new(net);
        let mut best = Vec::new();
        let (s, used, _) =
            r.relax_with_restarts(&fields, &start, &params.relax, restarts, &mut best)?;
        let time_us = t0.elapsed().as_secs_f64() * 1e6;
        let x = r.points();
        let within_schema = o.hands.iter().all(|&(h, g, b)| match (params.trust, g) {
            (Trust::Goals, Some(g)) => {
                let hand = &opt.points[g];
                // The hand's target and, for a pose goal, its markers' (they follow it).
                targets
                    .iter()
                    .filter(|(p, _)| params.orientation.is_some() || p == hand)
                    .all(|(_, t)| known::within(&b, *t))
            }
            _ => known::within(&b, [x[3 * h], x[3 * h + 1], x[3 * h + 2]]),
        });
        Ok(MeansOutcome {
            means: opt.label.clone(),
            verdict: s.verdict,
            residual_mm: s.residual_mm,
            within_schema,
            q: r.posture().to_vec(),
            joints: net.joints.clone(),
            restarts: used,
            time_us,
        })
    }

    /// Where the chosen means truly puts its point (the true body at the imagined posture; with
    /// a tool, its true tip from where the true hands hold it) and how far that is from `goal`
    /// (mm, its first goal point's).
    pub fn executed(&self, plan: &ReachPlan<L>, goal: P3) -> Result<Option<(P3, f64)>> {
        let Some(c) = plan.chosen else {
            return Ok(None);
        };
        let m = plan
            .tried
            .get(c)
            .ok_or_else(|| Error::Invalid("the plan's choice is not among its means".into()))?;
        let o = self
            .options
            .iter()
            .map(|o| &o.option)
            .find(|o| o.label == m.means)
            .ok_or_else(|| Error::Invalid("the plan is not from this planner".into()))?;
        let x = match &o.tool {
            Some((t, held)) => {
                let held: Vec<usize> = held
                    .iter()
                    .map(|p| o.twin.truth.point_index(p))
                    .collect::<Result<_>>()?;
                t.tip(&o.twin.true_positions(&m.q, &held)?)
            }
            None => {
                let p = o.twin.truth.point_index(&o.points[0])?;
                let x = o.twin.true_positions(&m.q, &[p])?;
                [x[0], x[1], x[2]]
            }
        };
        Ok(Some((x, dist(x, goal))))
    }
}
