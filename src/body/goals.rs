//! Goals for several points at once (both hands, a hand and its wrist, a tool tip and its grip),
//! tools held by the body, the hand's approach direction, where the body model is trusted, and a
//! recorded reach as the trajectory file holds it.
//!
//! ```
//! use bodyschema::body::{Body, PointGoals};
//! use bodyschema::body::Arms;
//!
//! // Both of the iCub's hands at once, the torso shared, through the shipped schema (the left
//! // arm by the mirror rule).
//! let body = Body::builtin("icub").arms(Arms::Both, true).shipped().build()?;
//! let goals = PointGoals::new(
//!     &["r_palm", "l_palm"],
//!     &[vec![[-0.30, 0.08, 0.04], [-0.30, -0.08, 0.04]]],
//! )?;
//! let r = &body.reach_points(&goals)?[0];
//! assert!(r.reached());
//! assert!(r.true_miss_m(1, [-0.30, -0.08, 0.04]) < 1e-3);
//! # Ok::<(), bodyschema::Error>(())
//! ```

use super::Body;
use crate::error::{Error, Result};
use crate::io::trajectory::{RobotSource, TrajectoryFile};
use crate::kinematics::Side;
use crate::pmp::batch::{BatchParams, Goal, reach_all};
use crate::pmp::preset::Knowledge;
use crate::pmp::tool::{self, RigidTool};
use crate::pmp::{
    Attractor, Fields, JointField, RelaxParams, Relaxation, Stiffness, Trajectory, Verdict,
};
use crate::schema::Schema;
use crate::schema::eval::{self as known, Box6};

/// Targets for several of the body's points at once: the points pulled, and one row of targets
/// per goal. Held in mm, the PMP core's unit, so that a caller speaking mm (the command line)
/// reaches exactly the targets it read; [`PointGoals::new`] takes metres.
#[derive(Debug, Clone, PartialEq)]
pub struct PointGoals {
    points: Vec<String>,
    rows_mm: Vec<Vec<[f64; 3]>>,
}

impl PointGoals {
    /// Goals for `points`, one row of targets (m, the root frame) per goal, a target per point.
    pub fn new(points: &[&str], rows_m: &[Vec<[f64; 3]>]) -> Result<PointGoals> {
        let rows: Vec<Vec<[f64; 3]>> = rows_m
            .iter()
            .map(|r| r.iter().map(|t| t.map(|v| v * 1e3)).collect())
            .collect();
        PointGoals::mm(points, rows)
    }

    /// [`PointGoals::new`] with the targets in mm.
    pub fn mm(points: &[&str], rows_mm: Vec<Vec<[f64; 3]>>) -> Result<PointGoals> {
        if points.is_empty() {
            return Err(Error::Invalid("goals: name at least one point".into()));
        }
        if let Some((i, r)) = rows_mm
            .iter()
            .enumerate()
            .find(|(_, r)| r.len() != points.len())
        {
            return Err(Error::Invalid(format!(
                "goal {i}: {} targets for {} points ({})",
                r.len(),
                points.len(),
                points.join(", ")
            )));
        }
        Ok(PointGoals {
            points: points.iter().map(|p| p.to_string()).collect(),
            rows_mm,
        })
    }

    /// The points pulled, in target order.
    pub fn points(&self) -> &[String] {
        &self.points
    }
    /// Number of goals.
    pub fn len(&self) -> usize {
        self.rows_mm.len()
    }
    /// Whether there is no goal.
    pub fn is_empty(&self) -> bool {
        self.rows_mm.is_empty()
    }
    /// Goal `i`'s targets (mm), in [`PointGoals::points`] order.
    pub fn targets_mm(&self, i: usize) -> &[[f64; 3]] {
        &self.rows_mm[i]
    }
}

/// One multi-point reach's outcome, in metres and radians.
#[derive(Debug, Clone, PartialEq)]
pub struct PointsReach {
    /// The final posture (rad, or m for a prismatic joint), in [`Body::joint_names`] order.
    pub q: Vec<f64>,
    /// Where the body model puts each goal point at `q` (m), in [`PointGoals::points`] order.
    pub points_m: Vec<[f64; 3]>,
    /// Where the description puts each of them (m).
    pub true_points_m: Vec<[f64; 3]>,
    /// The body model's largest distance of a point from its target at the end (m).
    pub residual_m: f64,
    /// How the relaxation ended: reached, or out of reach.
    pub verdict: Verdict,
    /// Imagined restarts it took (0: reached from the start posture).
    pub restarts: usize,
    /// Relaxation steps of the kept relaxation.
    pub steps: usize,
    /// The imagined restart whose relaxation was kept (`None`: the start posture's).
    pub start: Option<usize>,
    /// Wall time of the reach, restarts included (s).
    pub time_s: f64,
    /// How sure the body model is of where the goal points end (the least sure of them),
    /// against the reach tolerance; `None` without a posterior.
    pub sureness: Option<super::Sureness>,
}

impl PointsReach {
    /// Whether the body model reached every target within the reach tolerance.
    pub fn reached(&self) -> bool {
        self.verdict == Verdict::Reached
    }
    /// Whether the schema is unsure where the goal points end; false without a posterior.
    pub fn unsure(&self) -> bool {
        self.sureness.as_ref().is_some_and(|s| s.unsure)
    }
    /// The description's point `k` from `target_m` (m).
    pub fn true_miss_m(&self, k: usize, target_m: [f64; 3]) -> f64 {
        let p = self.true_points_m[k];
        (0..3)
            .map(|a| (p[a] - target_m[a]).powi(2))
            .sum::<f64>()
            .sqrt()
    }
}

/// Where the hand comes from: a second attractor on the wrist, displaced from the palm's target
/// by the palm–wrist distance at the start posture.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Approach {
    /// The wrist above the palm (pick from above).
    Above,
    /// The wrist beside the palm, outward from the body.
    Side,
}

/// A body point ending outside the volume its schema was learnt in: there the schema
/// extrapolates, and its "reached" is not to be trusted.
#[derive(Debug, Clone, PartialEq)]
pub struct Extrapolation {
    /// The point.
    pub point: String,
    /// Where the body model puts it (mm).
    pub at_mm: [f64; 3],
    /// The volume its schema was learnt in (mm: x min, x max, y min, y max, z min, z max).
    pub box_mm: Box6,
}

/// A reach recorded sample by sample: the motion as the PMP core keeps it (mm) and as the
/// trajectory file holds it (with the robot, the knowledge, the targets and trusted boxes).
#[derive(Debug, Clone)]
pub struct Recording {
    /// The motion (points in mm).
    pub trajectory: Trajectory,
    /// The trajectory file's content.
    pub file: TrajectoryFile,
}

impl Body {
    /// The points a goal pulls by default, one target each: the first point of a chain; each
    /// arm's palm for the iCub's arms; a tool's tip once one is attached.
    pub fn goal_points(&self) -> Vec<&str> {
        self.hands.iter().map(String::as_str).collect()
    }

    /// Goals over [`Body::goal_points`] from one row of targets (mm) per goal; a stick's goals
    /// also hold its grip (the hands' distance it was picked up with).
    pub fn goals_mm(&self, rows_mm: Vec<Vec<[f64; 3]>>) -> Result<PointGoals> {
        let mut points = self.goal_points();
        let mut rows = rows_mm;
        if let Some(grip) = self.grip_mm {
            points.push("grip");
            for r in &mut rows {
                r.push(grip);
            }
        }
        PointGoals::mm(&points, rows)
    }

    /// Reaches every goal, each from the start posture, in parallel on all cores.
    pub fn reach_points(&self, goals: &PointGoals) -> Result<Vec<PointsReach>> {
        self.reach_points_from(goals, &self.start)
    }

    /// [`Body::reach_points`] from `start` (within the joint limits).
    pub fn reach_points_from(&self, goals: &PointGoals, start: &[f64]) -> Result<Vec<PointsReach>> {
        self.reach_points_with(goals, start, &self.relax, &self.restarts)
    }

    /// [`Body::reach_points_from`] relaxing by `relax`, trying `restarts` in turn.
    pub(super) fn reach_points_with(
        &self,
        goals: &PointGoals,
        start: &[f64],
        relax: &RelaxParams,
        restarts: &[Vec<f64>],
    ) -> Result<Vec<PointsReach>> {
        let net = &self.twin.body;
        let batch: Vec<Goal> = goals
            .rows_mm
            .iter()
            .map(|r| Goal { targets: r.clone() })
            .collect();
        let params = BatchParams {
            relax: relax.clone(),
            points: goals.points.clone(),
            stiffness: Stiffness::Isotropic(1.0),
            joint_field: JointField::default(),
            restarts: restarts.to_vec(),
        };
        let results = reach_all(net, &batch, start, &params)?;
        let idx = self.point_indices(&goals.points)?;
        let mut tws = self.twin.truth.workspace();
        results
            .into_iter()
            .map(|r| {
                self.twin.truth.positions(&mut tws, &r.q)?;
                let sureness = self.sureness_at(&r.q, &goals.points, relax.reach_tolerance_mm)?;
                Ok(PointsReach {
                    sureness,
                    points_m: r.reached.chunks_exact(3).map(m_of).collect(),
                    true_points_m: idx
                        .iter()
                        .map(|&p| m_of(&tws.x[3 * p..3 * p + 3]))
                        .collect(),
                    residual_m: r.residual_mm * 1e-3,
                    verdict: r.verdict,
                    restarts: r.restarts,
                    steps: r.steps,
                    start: r.start,
                    time_s: r.time_us * 1e-6,
                    q: r.q,
                })
            })
            .collect()
    }

    /// Where the networks hold each of `points` (the body model and its description list the
    /// same points in the same order).
    pub(super) fn point_indices(&self, points: &[String]) -> Result<Vec<usize>> {
        points
            .iter()
            .map(|p| self.twin.body.point_index(p))
            .collect()
    }

    /// Whether goal `i` of `goals` lies where the body model is trusted: each goal point's
    /// target inside that point's trusted volume ([`Body::trusted_boxes_mm`], widened by
    /// [`known::MARGIN_MM`]). A point with no volume (the exact body, a tool's grip) is trusted
    /// everywhere. Outside, a schema's "reached" is extrapolation.
    pub fn goal_trusted(&self, goals: &PointGoals, i: usize) -> bool {
        let points = &self.twin.body.points;
        goals.points.iter().zip(&goals.rows_mm[i]).all(|(p, t)| {
            let b = points
                .iter()
                .position(|q| q == p)
                .and_then(|k| self.trusted[k]);
            known::within(&b, *t)
        })
    }

    /// `goals` with the hand's approach: for each hand, its arm's second point (the iCub's
    /// wrist, as the robot file's `[arms]` lists the arm's points) pulled to the hand's target
    /// displaced by their distance at the start posture (the description's), above the hand or
    /// beside it, outward. Needs that point among the body's points.
    pub fn with_approach(&self, goals: &PointGoals, approach: Approach) -> Result<PointGoals> {
        let model = self.chain.model();
        let arms = model
            .two_arms()
            .map_err(|e| Error::Invalid(format!("the approach pulls each hand's wrist: {e}")))?;
        let truth = &self.twin.truth;
        let mut ws = truth.workspace();
        truth.positions(&mut ws, &self.start)?;
        let mut points = goals.points.clone();
        let mut offsets = Vec::new();
        for p in &goals.points {
            let side = model.side_of_frame(p).ok_or_else(|| {
                Error::Invalid(format!(
                    "the approach: '{p}' is on neither arm of robot '{}'",
                    model.name
                ))
            })?;
            let arm = arms.arm(side);
            let w = arm.points.get(1).cloned().ok_or_else(|| {
                Error::Invalid(format!(
                    "the approach needs a second point of chain '{}' beside its hand '{}'",
                    arm.chain,
                    arm.hand()
                ))
            })?;
            let have = &self.twin.body.points;
            if !have.contains(&w) {
                return Err(Error::Invalid(format!(
                    "the approach needs the wrist point '{w}', which the body does not give \
                     (its points: {}); use the exact body or a schema learnt with the points \
                     {p},{w}",
                    have.join(", ")
                )));
            }
            let (ip, iw) = (truth.point_index(p)?, truth.point_index(&w)?);
            let d = (0..3)
                .map(|k| (ws.x[3 * ip + k] - ws.x[3 * iw + k]).powi(2))
                .sum::<f64>()
                .sqrt();
            offsets.push(match approach {
                Approach::Above => [0.0, 0.0, d],
                // Outward: the root frame's y points to the robot's right (the mirror rule's y).
                Approach::Side if side == Side::Left => [0.0, -d, 0.0],
                Approach::Side => [0.0, d, 0.0],
            });
            points.push(w);
        }
        let rows = goals
            .rows_mm
            .iter()
            .map(|r| {
                let extra = r
                    .iter()
                    .zip(&offsets)
                    .map(|(t, o)| [t[0] + o[0], t[1] + o[1], t[2] + o[2]]);
                r.iter().copied().chain(extra).collect()
            })
            .collect();
        let pts: Vec<&str> = points.iter().map(String::as_str).collect();
        PointGoals::mm(&pts, rows)
    }

    /// The arms that hold a tool: the robot's `[arms]`.
    fn tool_arms(&self) -> Result<&crate::kinematics::TwoArms> {
        self.chain
            .model()
            .two_arms()
            .map_err(|e| Error::Invalid(format!("a tool is held in the arms' hands: {e}")))
    }

    /// Checks that the body holds `tool`: its holding points are among the body's.
    pub fn check_tool(&self, tool: RigidTool) -> Result<()> {
        tool.validate()?;
        let have = &self.twin.body.points;
        if let Some(p) = tool
            .held_at(self.tool_arms()?)?
            .iter()
            .find(|p| !have.iter().any(|h| h == *p))
        {
            return Err(Error::Invalid(format!(
                "the {} is held at '{p}', which the body does not give (points: {}); {}",
                tool.name(),
                have.join(", "),
                match tool {
                    RigidTool::Stick { .. } => "hold it with both arms",
                    RigidTool::Rod { .. } => "use the exact body or a schema with the wrist",
                }
            )));
        }
        Ok(())
    }

    /// Learns `tool`'s map from the hands to its tip by practising with it on the description
    /// from the start posture (4,000 samples, a 6-16-3 logistic network; seeded).
    pub fn learn_tool(&self, tool: RigidTool) -> Result<Schema> {
        self.check_tool(tool)?;
        tool::learn_on(tool, &self.twin.truth, &self.start, 1, self.tool_arms()?)
    }

    /// Makes `tool` (its learnt map) part of the body and of the description, distal to the
    /// points holding it. From then on a goal pulls the tool's tip ([`Body::goal_points`]); a
    /// stick's goals also keep the grip it was picked up with at the start posture.
    pub fn attach_tool(&mut self, tool: RigidTool, map: &Schema) -> Result<()> {
        self.check_tool(tool)?;
        let before: Vec<(String, Option<Box6>)> = self
            .twin
            .body
            .points
            .iter()
            .cloned()
            .zip(self.trusted.iter().copied())
            .collect();
        let arms = self.tool_arms()?.clone();
        self.grip_mm = tool::attach(&mut self.twin, tool, map, &self.start, &arms)?;
        // The tool's points were never learnt in a box: trusted as the tool map is.
        self.trusted = self
            .twin
            .body
            .points
            .iter()
            .map(|p| before.iter().find(|(n, _)| n == p).and_then(|(_, b)| *b))
            .collect();
        self.hands = vec![tool.tip_point()];
        Ok(())
    }

    /// Each point's trusted volume (mm: x min, x max, y min, y max, z min, z max, the schema's
    /// metadata's unit), in [`Body::point_names`] order: the box its schema was learnt in, the
    /// iCub's other arm's mirrored; `None` where the body model is trusted everywhere (the
    /// exact body, a schema learnt over the whole joint range, a tool).
    pub fn trusted_boxes_mm(&self) -> Vec<(&str, Option<Box6>)> {
        self.twin
            .body
            .points
            .iter()
            .map(String::as_str)
            .zip(self.trusted.iter().copied())
            .collect()
    }

    /// The points the body model puts outside their trusted volume (widened by
    /// [`known::MARGIN_MM`]) at posture `q`.
    pub fn extrapolations(&self, q: &[f64]) -> Result<Vec<Extrapolation>> {
        let net = &self.twin.body;
        let mut ws = net.workspace();
        net.positions(&mut ws, q)?;
        Ok(net
            .points
            .iter()
            .enumerate()
            .zip(&self.trusted)
            .filter_map(|((k, p), b)| {
                let x = [ws.x[3 * k], ws.x[3 * k + 1], ws.x[3 * k + 2]];
                match b {
                    Some(b) if !known::within(&Some(*b), x) => Some(Extrapolation {
                        point: p.clone(),
                        at_mm: x,
                        box_mm: *b,
                    }),
                    _ => None,
                }
            })
            .collect())
    }

    /// How the trajectory file names the robot (`None`: a description the caller loaded).
    pub fn robot_source(&self) -> Option<RobotSource> {
        self.robot.clone()
    }

    /// Records goal `i` of `goals` as `reach` (one of [`Body::reach_points`]' results, from the
    /// start posture) ran it, in `steps` motion steps: from the start posture, or from the
    /// imagined restart's posture when a restart's relaxation was kept.
    pub fn record_points(
        &self,
        goals: &PointGoals,
        i: usize,
        reach: &PointsReach,
        steps: usize,
    ) -> Result<Recording> {
        let net = &self.twin.body;
        let row = goals
            .rows_mm
            .get(i)
            .ok_or_else(|| Error::Invalid(format!("goal {i}: there are {} goals", goals.len())))?;
        let from = match reach.start {
            Some(k) => self.restarts.get(k).ok_or_else(|| {
                Error::Invalid(format!("restart {k}: the body has {}", self.restarts.len()))
            })?,
            None => &self.start,
        };
        let fields = Fields {
            attractors: goals
                .points
                .iter()
                .zip(row)
                .map(|(p, t)| Attractor::new(net, p, *t, Stiffness::Isotropic(1.0)))
                .collect::<Result<_>>()?,
            joint: JointField::default(),
        };
        let mut params = self.relax.clone();
        params.steps = steps;
        let mut trajectory = Trajectory::default();
        Relaxation::new(net).relax(&fields, from, &params, Some(&mut trajectory))?;
        let targets: Vec<(String, [f64; 3])> = goals
            .points
            .iter()
            .cloned()
            .zip(row.iter().copied())
            .collect();
        let knowledge = match self.knowledge {
            Knowledge::Schema(_) => "its schema",
            Knowledge::Exact => "its exact kinematics",
        };
        let mut file = trajectory.to_file(
            net,
            self.robot_source(),
            Some(knowledge.to_string()),
            &targets,
        );
        for (p, b) in self.trusted_boxes_mm() {
            if let Some(b) = b {
                file.trusted_box_mm.insert(p.to_string(), b);
            }
        }
        Ok(Recording { trajectory, file })
    }
}

/// Three mm values as metres.
fn m_of(x: &[f64]) -> [f64; 3] {
    [x[0] * 1e-3, x[1] * 1e-3, x[2] * 1e-3]
}
