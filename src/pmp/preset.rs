//! Ready-made networks for the built-in bodies: one chain of any robot, and the iCub's arms with
//! the shared torso (one arm, or both with the sum and assignment nodes on the torso).

use std::sync::Arc;

use super::body::{BodyMap, LearntMap};
use super::network::{PmpNetwork, Segment};
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model};
use crate::schema::Schema;
use crate::schema::mirror::MirroredSchema;

/// Which arm(s) of the iCub take part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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

/// The iCub's torso joints, in the torso segment's order.
pub const ICUB_TORSO: [&str; 3] = ["torso_pitch", "torso_roll", "torso_yaw"];
const ARM: [&str; 7] = [
    "shoulder_pitch",
    "shoulder_roll",
    "shoulder_yaw",
    "elbow",
    "wrist_prosup",
    "wrist_pitch",
    "wrist_yaw",
];

/// Relative admittances of the iCub preset: the arms take most of the motion and the torso
/// follows when the arm alone cannot reach (the original code's torso admittances are 1–10 % of
/// the arm's; facts §4.4, §5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcubAdmittance {
    /// Admittance of every arm joint (relative to the torso's).
    pub arm: f64,
    /// Per torso joint (pitch, roll, yaw); 0 freezes.
    pub torso: [f64; 3],
}

impl Default for IcubAdmittance {
    fn default() -> Self {
        IcubAdmittance {
            arm: 1.0,
            torso: [1.0, 1.0, 1.0],
        }
    }
}

fn side_joints(side: char) -> Vec<String> {
    ARM.iter().map(|j| format!("{side}_{j}")).collect()
}

/// The iCub network: segment `torso` and one segment per arm (`right_arm`, `left_arm`), one
/// effector per arm over torso + arm. With both arms, the torso is the shared segment.
/// `points` selects the effector points of an exact body (default: the palm); a schema gives the
/// points it was trained on.
pub fn icub(
    model: &Arc<Model>,
    arms: Arms,
    knowledge: &Knowledge,
    admittance: IcubAdmittance,
    torso_on: bool,
    exact_points: &[&str],
) -> Result<PmpNetwork> {
    if let Knowledge::Schema(s) = knowledge
        && s.meta.robot != model.name
    {
        return Err(Error::Invalid(format!(
            "schema was learnt for robot '{}', not '{}'",
            s.meta.robot, model.name
        )));
    }
    let mut torso = Segment::of_model(model, "torso", &ICUB_TORSO, 1.0)?;
    for (a, v) in torso.admittance.iter_mut().zip(admittance.torso) {
        *a = if torso_on { v } else { 0.0 };
    }
    let mut b = PmpNetwork::builder().segment(torso);
    let sides: &[char] = match arms {
        Arms::Right => &['r'],
        Arms::Left => &['l'],
        Arms::Both => &['r', 'l'],
    };
    for &side in sides {
        let joints = side_joints(side);
        let names: Vec<&str> = joints.iter().map(String::as_str).collect();
        let seg_name = if side == 'r' { "right_arm" } else { "left_arm" };
        b = b.segment(Segment::of_model(model, seg_name, &names, admittance.arm)?);
        let map = match knowledge {
            Knowledge::Exact => {
                let chain_name = if side == 'r' {
                    "right_arm_torso"
                } else {
                    "left_arm_torso"
                };
                let chain = Chain::named(model.clone(), chain_name)?;
                let pts: Vec<String> = if exact_points.is_empty() {
                    vec![format!("{side}_palm")]
                } else {
                    exact_points
                        .iter()
                        .filter(|p| p.starts_with(&format!("{side}_")))
                        .map(|p| p.to_string())
                        .collect()
                };
                let pts: Vec<&str> = pts.iter().map(String::as_str).collect();
                BodyMap::Exact(chain.with_points(&pts)?)
            }
            Knowledge::Schema(schema) => {
                let own = schema.meta.joints.iter().any(|j| j.starts_with(side));
                if own {
                    BodyMap::Learnt(LearntMap::from_schema(schema)?)
                } else {
                    BodyMap::Learnt(LearntMap::mirrored(&MirroredSchema::icub_other_arm(
                        (**schema).clone(),
                    )?)?)
                }
            }
        };
        b = b.effector(seg_name, map, &["torso", seg_name]);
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

/// The iCub start posture of the reaching reports: DARWIN's initial posture, the hands in front
/// of the body, as the iCub's robot file gives it (`[start]` in `robots/icub.toml`: torso 0,
/// shoulder pitch −80°, roll 45°, yaw 20°, elbow 70°, wrist 0; facts §5). A joint the iCub does
/// not have starts at 0.
pub fn icub_start(net: &PmpNetwork) -> Vec<f64> {
    static ICUB: std::sync::OnceLock<Option<Arc<Model>>> = std::sync::OnceLock::new();
    let icub = ICUB.get_or_init(|| crate::kinematics::builtin::load("icub").ok());
    net.joints
        .iter()
        .map(|j| {
            icub.as_ref()
                .and_then(|m| m.joints.iter().find(|mj| &mj.name == j))
                .and_then(|mj| mj.start)
                .unwrap_or(0.0)
        })
        .collect()
}

/// Whether a robot of this name is the iCub (or one of its versions), which starts at DARWIN's
/// posture.
pub fn is_icub(robot: &str) -> bool {
    robot.starts_with("icub")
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

/// [`icub`] and its exact twin.
pub fn icub_twin(
    model: &Arc<Model>,
    arms: Arms,
    knowledge: &Knowledge,
    admittance: IcubAdmittance,
    torso_on: bool,
    exact_points: &[&str],
) -> Result<Twin> {
    let body = icub(model, arms, knowledge, admittance, torso_on, exact_points)?;
    let pts: Vec<&str> = body.points.iter().map(String::as_str).collect();
    let truth = icub(model, arms, &Knowledge::Exact, admittance, torso_on, &pts)?;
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
