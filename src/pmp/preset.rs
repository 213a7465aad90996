//! Ready-made networks: one chain of any robot, and a robot's two arms over its shared torso as
//! its description declares them (one arm, or both with the sum and assignment nodes on the
//! torso).

use std::sync::Arc;

use super::forward_model::{BodyMap, LearntMap};
use super::network::{PmpNetwork, Segment};
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model, Side};
use crate::schema::Schema;
use crate::schema::mirror::MirroredSchema;

/// Which arm(s) of the iCub take part (`"right"`, `"left"` or `"both"` in a spec).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Arms {
    /// The right arm.
    Right,
    /// The left arm.
    Left,
    /// Both arms, sharing the torso.
    Both,
}

impl Arms {
    /// Parses `right`, `left` or `both`.
    pub fn parse(s: &str) -> Result<Arms> {
        match s {
            "right" => Ok(Arms::Right),
            "left" => Ok(Arms::Left),
            "both" => Ok(Arms::Both),
            _ => Err(Error::Invalid(format!(
                "arm '{s}' is not one of right, left, both"
            ))),
        }
    }
}

/// How the body is known: its exact kinematics, or a learnt schema.
#[derive(Debug, Clone)]
pub enum Knowledge {
    /// The exact kinematics of the description.
    Exact,
    /// A schema of one arm + torso (either side); the other side uses it by the mirror rule.
    Schema(Box<Schema>),
}

/// Relative admittances of the arms preset: the arms take most of the motion and the torso
/// follows when the arm alone cannot reach (the iCub's original code's torso admittances are
/// 1–10 % of the arm's; facts §4.4, §5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmsAdmittance {
    /// Admittance of every arm joint (relative to the torso's).
    pub arm: f64,
    /// Per torso joint, in the torso's order (the iCub's pitch, roll, yaw); 0 freezes. Joints of
    /// a longer torso beyond the third take the first value.
    pub torso: [f64; 3],
}

impl Default for ArmsAdmittance {
    fn default() -> Self {
        ArmsAdmittance {
            arm: 1.0,
            torso: [1.0, 1.0, 1.0],
        }
    }
}

/// The sides that take part.
fn sides(arms: Arms) -> &'static [Side] {
    match arms {
        Arms::Right => &[Side::Right],
        Arms::Left => &[Side::Left],
        Arms::Both => &[Side::Right, Side::Left],
    }
}

/// A robot's two arms over its torso, as its description declares them ([`Model::arms`]):
/// segment `torso` and one segment per arm (`right_arm`, `left_arm`), one effector per arm over
/// torso + arm. With both arms, the torso is the shared segment. `exact_points` selects the
/// effector points of an exact body (default: each arm's hand); a schema gives the points it was
/// trained on, and a schema of one arm drives the other by the description's mirror rule.
pub fn two_arms(
    model: &Arc<Model>,
    arms: Arms,
    knowledge: &Knowledge,
    admittance: ArmsAdmittance,
    torso_on: bool,
    exact_points: &[&str],
) -> Result<PmpNetwork> {
    let anatomy = model.two_arms()?;
    if let Knowledge::Schema(s) = knowledge
        && s.meta.robot != model.name
    {
        return Err(Error::Invalid(format!(
            "schema was learnt for robot '{}', not '{}'",
            s.meta.robot, model.name
        )));
    }
    let torso_joints: Vec<&str> = anatomy.torso.iter().map(String::as_str).collect();
    let mut torso = Segment::of_model(model, "torso", &torso_joints, 1.0)?;
    for (i, a) in torso.admittance.iter_mut().enumerate() {
        let v = admittance
            .torso
            .get(i)
            .copied()
            .unwrap_or(admittance.torso[0]);
        *a = if torso_on { v } else { 0.0 };
    }
    let mut b = PmpNetwork::builder().segment(torso);
    for &side in sides(arms) {
        let arm = anatomy.arm(side);
        let names: Vec<&str> = arm.joints.iter().map(String::as_str).collect();
        let seg_name = format!("{}_arm", side.name());
        b = b.segment(Segment::of_model(model, &seg_name, &names, admittance.arm)?);
        let map = match knowledge {
            Knowledge::Exact => {
                let pts: Vec<&str> = if exact_points.is_empty() {
                    vec![arm.hand()]
                } else {
                    exact_points
                        .iter()
                        .copied()
                        .filter(|p| model.side_of_frame(p) == Some(side))
                        .collect()
                };
                let joints = anatomy.arm_with_torso(side);
                let joints: Vec<&str> = joints.iter().map(String::as_str).collect();
                let chain_name = format!("{}_arm_torso", side.name());
                BodyMap::Exact(Chain::new(model.clone(), &chain_name, &joints, &pts)?)
            }
            Knowledge::Schema(schema) => {
                let own = schema
                    .meta
                    .joints
                    .iter()
                    .any(|j| anatomy.side_of(j) == Some(side));
                if own {
                    BodyMap::Learnt(LearntMap::from_schema(schema)?)
                } else {
                    BodyMap::Learnt(LearntMap::mirrored(&MirroredSchema::other_arm(
                        (**schema).clone(),
                        model,
                    )?)?)
                }
            }
        };
        b = b.effector(&seg_name, map, &["torso", &seg_name]);
    }
    b.build()
}

/// One chain of any robot as a single segment (named after the chain) with one effector.
pub fn single_chain(chain: &Chain, knowledge: &Knowledge, admittance: f64) -> Result<PmpNetwork> {
    let joints: Vec<String> = chain.joint_names().map(str::to_string).collect();
    let names: Vec<&str> = joints.iter().map(String::as_str).collect();
    let seg = Segment::of_model(chain.model(), chain.name(), &names, admittance)?;
    let map = match knowledge {
        Knowledge::Exact => BodyMap::Exact(chain.clone()),
        Knowledge::Schema(s) => {
            s.check_chain(chain)?;
            BodyMap::Learnt(LearntMap::from_schema(s)?)
        }
    };
    PmpNetwork::builder()
        .segment(seg)
        .effector(chain.name(), map, &[chain.name()])
        .build()
}

/// The iCub start posture of the reaching reports for a network of the iCub's joints: DARWIN's
/// initial posture, the hands in front of the body, as the iCub's robot file gives it (`[start]`
/// in `robots/icub.toml`: torso 0, shoulder pitch −80°, roll 45°, yaw 20°, elbow 70°, wrist 0;
/// facts §5), by the start rule ([`default_start`] on the iCub's description). A network with a
/// joint the iCub does not have is not the iCub's: it gets no iCub angle, and starts as a robot
/// without `[start]` does, every joint at the middle of its limits.
pub fn icub_start(net: &PmpNetwork) -> Vec<f64> {
    static ICUB: std::sync::OnceLock<Option<Arc<Model>>> = std::sync::OnceLock::new();
    let icub = ICUB.get_or_init(|| crate::kinematics::builtin::load("icub").ok());
    match icub {
        Some(m) if net.joints.iter().all(|j| m.joint_index(j).is_ok()) => default_start(m, net),
        _ => net.limits.iter().map(|l| l.mid()).collect(),
    }
}

/// Where a reach of `net`'s joints (rad, or m for a prismatic joint) on the robot `model`
/// starts unless told otherwise, for every caller (the front door, the service, task files):
/// each joint where the robot file's `[start]` puts it (the iCub's is DARWIN's posture, the
/// hands in front of the body), else at the middle of its limits, away from both stops (a
/// joint's home, 0 for a URDF, can sit on a limit or on a wrist singularity). Where that
/// posture is outside `net`'s limits (a schema's babbling ranges), every joint starts at the
/// middle of its limits.
pub fn default_start(model: &Model, net: &PmpNetwork) -> Vec<f64> {
    let q: Vec<f64> = net
        .joints
        .iter()
        .zip(&net.limits)
        .map(|(j, l)| {
            model
                .joints
                .iter()
                .find(|mj| &mj.name == j)
                .and_then(|mj| mj.start)
                .unwrap_or(l.mid())
        })
        .collect();
    if net.check_posture(&q).is_ok() {
        return q;
    }
    net.limits.iter().map(|l| l.mid()).collect()
}

/// A body to relax through and its exact twin (same joints and points), which judges the result:
/// for a learnt body the twin gives the true position the final posture puts the hand at.
#[derive(Debug, Clone)]
pub struct Twin {
    /// The network relaxed through (learnt or exact).
    pub body: PmpNetwork,
    /// Its exact twin, which judges the final posture.
    pub truth: PmpNetwork,
}

/// [`two_arms`] and its exact twin.
pub fn two_arms_twin(
    model: &Arc<Model>,
    arms: Arms,
    knowledge: &Knowledge,
    admittance: ArmsAdmittance,
    torso_on: bool,
    exact_points: &[&str],
) -> Result<Twin> {
    let body = two_arms(model, arms, knowledge, admittance, torso_on, exact_points)?;
    let pts: Vec<&str> = body.points.iter().map(String::as_str).collect();
    let truth = two_arms(model, arms, &Knowledge::Exact, admittance, torso_on, &pts)?;
    Ok(Twin { body, truth })
}

/// [`single_chain`] and its exact twin (the chain with the schema's points).
pub fn chain_twin(chain: &Chain, knowledge: &Knowledge) -> Result<Twin> {
    let chain = match knowledge {
        Knowledge::Schema(s) => {
            let pts = s.points();
            let pts: Vec<&str> = pts.iter().map(String::as_str).collect();
            chain.with_points(&pts)?
        }
        Knowledge::Exact => chain.clone(),
    };
    Ok(Twin {
        body: single_chain(&chain, knowledge, 1.0)?,
        truth: single_chain(&chain, &Knowledge::Exact, 1.0)?,
    })
}

impl Twin {
    /// Keeps both networks' joints within the ranges a schema was babbled in, where it is right
    /// (no change for the exact body or a schema learnt over the whole limits).
    pub fn within_training_ranges(mut self, knowledge: &Knowledge) -> Result<Twin> {
        if let Knowledge::Schema(s) = knowledge
            && let Some(r) = crate::schema::eval::training_ranges(s)
        {
            self.body.restrict_limits(&r)?;
            self.truth.restrict_limits(&r)?;
        }
        Ok(self)
    }

    /// True positions (mm) of the named points at posture `q`, three per point.
    pub fn true_positions(&self, q: &[f64], points: &[usize]) -> Result<Vec<f64>> {
        let mut ws = self.truth.workspace();
        self.truth.positions(&mut ws, q)?;
        Ok(points
            .iter()
            .flat_map(|&p| ws.x[3 * p..3 * p + 3].to_vec())
            .collect())
    }
}
