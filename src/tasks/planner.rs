//! Choosing how to reach (SPEC §6, imagination): a goal is imagined with each means in turn,
//! cheapest first — the right arm, the left arm (the torso frozen), each arm with the torso
//! recruited, then a stick held in both hands — and the first that reaches it in the body schema,
//! with every hand inside the volume its schema was learnt in, is chosen. Nothing moves: the
//! plan says which chain to use, whether the torso joins, whether a tool is needed, or that no
//! means reaches the goal.

use std::sync::Arc;

use super::geometry::{P3, dist};
use crate::error::{Error, Result};
use crate::kinematics::Model;
use crate::pmp::preset::{self, Arms, IcubAdmittance, Knowledge, Twin};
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

struct Option_ {
    means: Means,
    twin: Twin,
    /// The goal's point, and for the stick the grip to hold.
    point: String,
    grip: Option<[f64; 3]>,
    start: Vec<f64>,
    restarts: Vec<Vec<f64>>,
    /// The hands and the learnt volume each must stay in (mm box), if known.
    hands: Vec<(usize, Option<[f64; 6]>)>,
}

/// What imagination found for one means.
#[derive(Debug, Clone, PartialEq)]
pub struct MeansOutcome {
    /// The means imagined.
    pub means: Means,
    /// Whether the body schema reached the goal with it.
    pub verdict: Verdict,
    /// The largest goal residual in the body schema (mm).
    pub residual_mm: f64,
    /// Every hand ends inside the volume its schema was learnt in.
    pub within_schema: bool,
    /// The imagined final posture, in `joints` order.
    pub q: Vec<f64>,
    /// The network's joints, the order of `q`.
    pub joints: Vec<String>,
}

impl MeansOutcome {
    /// Whether the means reaches the goal with every hand inside its learnt volume.
    pub fn accepted(&self) -> bool {
        self.verdict == Verdict::Reached && self.within_schema
    }
}

/// The means tried (in order, up to the chosen one) and the choice.
#[derive(Debug, Clone, PartialEq)]
pub struct ReachPlan {
    /// The outcomes, cheapest means first.
    pub tried: Vec<MeansOutcome>,
    /// Index into `tried`; `None`: no means reaches the goal.
    pub chosen: Option<usize>,
}

/// The iCub's means of reaching, each a body (schema or exact) with its exact twin.
pub struct ReachPlanner {
    options: Vec<Option_>,
}

impl ReachPlanner {
    /// The iCub's arms (and, with `stick`, a stick `beyond_mm` long past the right palm, its map
    /// learnt by practice on the true body) through `knowledge`.
    pub fn icub(
        model: &Arc<Model>,
        knowledge: &Knowledge,
        stick: Option<f64>,
        seed: u64,
    ) -> Result<ReachPlanner> {
        let (right_box, left_box) = super::known::icub_arms(knowledge);
        let mk = |arms, torso| {
            preset::icub_twin(
                model,
                arms,
                knowledge,
                IcubAdmittance::default(),
                torso,
                &[],
            )
        };
        let mut options = Vec::new();
        for torso in [false, true] {
            for (arm, point, b) in [
                (Arms::Right, "r_palm", right_box),
                (Arms::Left, "l_palm", left_box),
            ] {
                let twin = mk(arm, torso)?;
                let start = preset::icub_start(&twin.body);
                let hand = twin.body.point_index(point)?;
                options.push(Option_ {
                    means: Means::Arm { arm, torso },
                    restarts: twin.body.random_postures(10, seed + options.len() as u64),
                    point: point.into(),
                    grip: None,
                    start,
                    hands: vec![(hand, b)],
                    twin,
                });
            }
        }
        if let Some(beyond_mm) = stick {
            if !(beyond_mm.is_finite() && beyond_mm > 0.0) {
                return Err(Error::Invalid(format!(
                    "stick length {beyond_mm} mm must be positive"
                )));
            }
            let t = RigidTool::Stick { beyond_mm };
            let mut twin = mk(Arms::Both, true)?;
            let start = preset::icub_start(&twin.body);
            let map: Schema = tool::learn_on(t, &twin.truth, &start, seed)?;
            let grip = tool::attach(&mut twin, t, &map, &start)?;
            let hands = vec![
                (twin.body.point_index("r_palm")?, right_box),
                (twin.body.point_index("l_palm")?, left_box),
            ];
            options.push(Option_ {
                means: Means::Stick { beyond_mm },
                restarts: twin.body.random_postures(10, seed + 9),
                point: t.tip_point(),
                grip,
                start,
                hands,
                twin,
            });
        }
        Ok(ReachPlanner { options })
    }

    /// The means, in the order they are tried.
    pub fn means(&self) -> Vec<Means> {
        self.options.iter().map(|o| o.means).collect()
    }

    fn fields(o: &Option_, goal: P3) -> Result<Fields> {
        let mut attractors = vec![Attractor::new(
            &o.twin.body,
            &o.point,
            goal,
            Stiffness::Isotropic(1.0),
        )?];
        if let Some(g) = o.grip {
            attractors.push(Attractor::new(
                &o.twin.body,
                "grip",
                g,
                Stiffness::Isotropic(1.0),
            )?);
        }
        Ok(Fields {
            attractors,
            joint: JointField::default(),
        })
    }

    /// Imagines `goal` (mm, the iCub's root frame) with each means in turn until one is accepted.
    pub fn plan(&self, goal: P3) -> Result<ReachPlan> {
        if goal.iter().any(|v| !v.is_finite()) {
            return Err(Error::Invalid(format!("goal {goal:?} mm must be finite")));
        }
        let mut tried = Vec::new();
        for o in &self.options {
            let fields = Self::fields(o, goal)?;
            let mut r = Relaxation::new(&o.twin.body);
            let mut best = Vec::new();
            let (s, _, _) = r.relax_with_restarts(
                &fields,
                &o.start,
                &RelaxParams::default(),
                &o.restarts,
                &mut best,
            )?;
            let x = r.points();
            let within_schema = o
                .hands
                .iter()
                .all(|(h, b)| super::known::within(b, [x[3 * h], x[3 * h + 1], x[3 * h + 2]]));
            let m = MeansOutcome {
                means: o.means,
                verdict: s.verdict,
                residual_mm: s.residual_mm,
                within_schema,
                q: r.posture().to_vec(),
                joints: o.twin.body.joints.clone(),
            };
            let done = m.accepted();
            tried.push(m);
            if done {
                return Ok(ReachPlan {
                    chosen: Some(tried.len() - 1),
                    tried,
                });
            }
        }
        Ok(ReachPlan {
            tried,
            chosen: None,
        })
    }

    /// Where the chosen means truly puts its point (the true body at the imagined posture) and
    /// how far that is from `goal` (mm).
    pub fn executed(&self, plan: &ReachPlan, goal: P3) -> Result<Option<(P3, f64)>> {
        let Some(c) = plan.chosen else {
            return Ok(None);
        };
        let m = &plan.tried[c];
        let o = self
            .options
            .iter()
            .find(|o| o.means == m.means)
            .ok_or_else(|| Error::Invalid("the plan is not from this planner".into()))?;
        let x = match m.means {
            // The real stick's tip, from where the true hands hold it.
            Means::Stick { beyond_mm } => {
                let t = RigidTool::Stick { beyond_mm };
                let held: Vec<usize> = t
                    .held_at()
                    .iter()
                    .map(|p| o.twin.truth.point_index(p))
                    .collect::<Result<_>>()?;
                t.tip(&o.twin.true_positions(&m.q, &held)?)
            }
            Means::Arm { .. } => {
                let p = o.twin.truth.point_index(&o.point)?;
                let x = o.twin.true_positions(&m.q, &[p])?;
                [x[0], x[1], x[2]]
            }
        };
        Ok(Some((x, dist(x, goal))))
    }
}
