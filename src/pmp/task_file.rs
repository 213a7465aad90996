//! Task files (TOML): a PMP network assembled from segments and effectors, its goals, joint field
//! and timing, written by users. Format `bodyschema-task/1`:
//!
//! ```toml
//! format = "bodyschema-task/1"
//! robot = "icub"                 # a built-in robot
//! start_deg = [0, 0, 0, -80, 45, 20, 70, 0, 0, 0, -80, 45, 20, 70, 0, 0, 0]   # optional
//!
//! [time]                         # optional
//! tau_s = 1.0
//! steps = 4
//! # neural = { beta = 0.75, gamma = 4.0 }   # the neural TBG instead of minimum jerk
//!
//! [[segment]]
//! name = "torso"
//! joints = ["torso_pitch", "torso_roll", "torso_yaw"]
//! admittance = 1.0               # one value, or one per joint; 0 freezes
//!
//! [[segment]]
//! name = "right_arm"
//! joints = ["r_shoulder_pitch", ...]
//!
//! [[effector]]
//! name = "right"
//! segments = ["torso", "right_arm"]   # its joints, in order
//! body = "exact"                 # or "shipped:icub-right_arm_torso", or a schema file
//! points = ["r_palm"]            # exact bodies: the points to use
//!
//! [[goal]]
//! point = "r_palm"
//! target_mm = [-300, 80, 40]
//! stiffness = 1.0                # or a 3×3 matrix [[..], [..], [..]]
//!
//! [joint_field]                  # optional
//! limit_margin = 0.05
//! limit_gain = 0.5
//! rest_deg = [...]               # optional, with rest_gain
//! rest_gain = 0.1
//! ```
//!
//! A learnt effector whose segments give the mirror image of the schema's joints (iCub: a right
//! arm schema for the left arm) uses the schema by the mirror rule.

use std::path::{Path, PathBuf};

use nalgebra::Matrix3;
use serde::Deserialize;

use super::field::{Attractor, Fields, JointField, RestPosture, Stiffness};
use super::forward_model::{BodyMap, LearntMap};
use super::network::{PmpNetwork, Segment};
use super::relax::RelaxParams;
use super::timebase::{NeuralTbg, TimeBase};
use crate::error::{Error, Result};
use crate::kinematics::{Chain, builtin};
use crate::schema::mirror::MirroredSchema;
use crate::schema::{Schema, shipped};

/// The format tag a task file must carry.
pub const FORMAT: &str = "bodyschema-task/1";

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TaskFile {
    format: String,
    robot: String,
    #[serde(default)]
    start_deg: Option<Vec<f64>>,
    #[serde(default)]
    time: Option<TimeSection>,
    segment: Vec<SegmentSection>,
    effector: Vec<EffectorSection>,
    goal: Vec<GoalSection>,
    #[serde(default)]
    joint_field: Option<JointFieldSection>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TimeSection {
    #[serde(default = "one")]
    tau_s: f64,
    #[serde(default)]
    steps: Option<usize>,
    #[serde(default)]
    neural: Option<NeuralSection>,
}

fn one() -> f64 {
    1.0
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct NeuralSection {
    beta: f64,
    gamma: f64,
    #[serde(default = "xi0")]
    xi0: f64,
}

fn xi0() -> f64 {
    1e-3
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum OneOrMany {
    One(f64),
    Many(Vec<f64>),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SegmentSection {
    name: String,
    joints: Vec<String>,
    #[serde(default)]
    admittance: Option<OneOrMany>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EffectorSection {
    name: String,
    segments: Vec<String>,
    body: String,
    #[serde(default)]
    points: Vec<String>,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum StiffnessSection {
    Scalar(f64),
    Matrix([[f64; 3]; 3]),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GoalSection {
    point: String,
    target_mm: [f64; 3],
    #[serde(default)]
    stiffness: Option<StiffnessSection>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct JointFieldSection {
    #[serde(default)]
    limit_margin: Option<f64>,
    #[serde(default)]
    limit_gain: Option<f64>,
    #[serde(default)]
    rest_deg: Option<Vec<f64>>,
    #[serde(default)]
    rest_gain: Option<f64>,
}

/// A task read from a file: the network, its fields, the relaxation parameters and the start.
#[derive(Debug, Clone)]
pub struct Task {
    /// The assembled network.
    pub network: PmpNetwork,
    /// The goals and the joint field.
    pub fields: Fields,
    /// Timing and integration settings.
    pub params: RelaxParams,
    /// The start posture (rad), one value per network joint.
    pub start: Vec<f64>,
    /// The file the task was read from.
    pub file: PathBuf,
    /// The built-in robot the task's segments are drawn from.
    pub model: std::sync::Arc<crate::kinematics::Model>,
}

fn bad(file: &Path, msg: String) -> Error {
    Error::Invalid(format!("task file {}: {msg}", file.display()))
}

impl Task {
    /// Reads and parses a task file (see [`Task::parse`]).
    pub fn load(path: &Path) -> Result<Task> {
        let text = crate::io::read_text(path, crate::io::SETTINGS_LIMIT, "task file")?;
        Task::parse(&text, path)
    }

    /// Parses a task file's text; `file` names it in errors and anchors relative schema paths.
    pub fn parse(text: &str, file: &Path) -> Result<Task> {
        let t: TaskFile = toml::from_str(text).map_err(|e| bad(file, e.to_string()))?;
        if t.format != FORMAT {
            return Err(bad(
                file,
                format!("format = '{}' is not '{FORMAT}'", t.format),
            ));
        }
        let model = builtin::load(&t.robot).map_err(|e| bad(file, format!("robot: {e}")))?;
        let network = network_of(&t, &model, file)?;
        if t.goal.len() > crate::pmp::relax::MAX_ATTRACTORS {
            return Err(bad(
                file,
                format!(
                    "{} [[goal]] sections; a task holds at most {} (each step's cost grows with \
                     the cube of their number)",
                    t.goal.len(),
                    crate::pmp::relax::MAX_ATTRACTORS
                ),
            ));
        }
        let attractors = attractors_of(&t.goal, &network, file)?;
        let joint = joint_field_of(t.joint_field.as_ref(), &network, file)?;
        let params = relax_params_of(t.time.as_ref(), file)?;
        let start: Vec<f64> = match &t.start_deg {
            Some(v) => v.iter().map(|d| d.to_radians()).collect(),
            None => super::preset::default_start(&model, &network),
        };
        network
            .check_posture(&start)
            .map_err(|e| bad(file, format!("start_deg: {e}")))?;
        Ok(Task {
            network,
            fields: Fields { attractors, joint },
            params,
            start,
            file: file.to_path_buf(),
            model,
        })
    }

    /// The same network with every learnt effector replaced by the exact kinematics of its joints
    /// and points: it judges where a learnt body really put its points.
    pub fn exact_twin(&self) -> Result<PmpNetwork> {
        self.network
            .rebuild(|e| {
                let joints = e.map.input_names();
                let jn: Vec<&str> = joints.iter().map(String::as_str).collect();
                let points = e.map.point_names();
                let pts: Vec<&str> = points.iter().map(String::as_str).collect();
                Ok(BodyMap::Exact(Chain::new(
                    self.model.clone(),
                    &e.name,
                    &jn,
                    &pts,
                )?))
            })?
            .build()
    }
}

/// The PMP network of a task file's segments and effectors.
fn network_of(
    t: &TaskFile,
    model: &std::sync::Arc<crate::kinematics::Model>,
    file: &Path,
) -> Result<PmpNetwork> {
    let mut b = PmpNetwork::builder();
    for (i, s) in t.segment.iter().enumerate() {
        let names: Vec<&str> = s.joints.iter().map(String::as_str).collect();
        let mut seg = Segment::of_model(model, &s.name, &names, 1.0)
            .map_err(|e| bad(file, format!("segment[{i}] '{}': {e}", s.name)))?;
        match &s.admittance {
            None => {}
            Some(OneOrMany::One(a)) => seg = seg.with_admittance(*a),
            Some(OneOrMany::Many(v)) => {
                if v.len() != seg.joints.len() {
                    return Err(bad(
                        file,
                        format!(
                            "segment[{i}] '{}': admittance has {} values for {} joints",
                            s.name,
                            v.len(),
                            seg.joints.len()
                        ),
                    ));
                }
                seg.admittance = v.clone();
            }
        }
        b = b.segment(seg);
    }
    for (i, e) in t.effector.iter().enumerate() {
        let joints: Vec<String> = e
            .segments
            .iter()
            .map(|s| {
                t.segment
                    .iter()
                    .find(|x| &x.name == s)
                    .map(|x| x.joints.clone())
                    .ok_or_else(|| {
                        bad(
                            file,
                            format!("effector[{i}] '{}': no segment named '{s}'", e.name),
                        )
                    })
            })
            .collect::<Result<Vec<_>>>()?
            .concat();
        let map = effector_map(model, e, &joints, file)
            .map_err(|err| bad(file, format!("effector[{i}] '{}': {err}", e.name)))?;
        let segs: Vec<&str> = e.segments.iter().map(String::as_str).collect();
        b = b.effector(&e.name, map, &segs);
    }
    b.build().map_err(|e| bad(file, e.to_string()))
}

/// The attractors of a task file's goals.
fn attractors_of(
    goals: &[GoalSection],
    network: &PmpNetwork,
    file: &Path,
) -> Result<Vec<Attractor>> {
    let mut attractors = Vec::new();
    for (i, g) in goals.iter().enumerate() {
        let k = match &g.stiffness {
            None => Stiffness::Isotropic(1.0),
            Some(StiffnessSection::Scalar(k)) => Stiffness::Isotropic(*k),
            Some(StiffnessSection::Matrix(m)) => {
                Stiffness::Matrix(Matrix3::from_fn(|r, c| m[r][c]))
            }
        };
        attractors.push(
            Attractor::new(network, &g.point, g.target_mm, k)
                .map_err(|e| bad(file, format!("goal[{i}]: {e}")))?,
        );
    }
    Ok(attractors)
}

/// The joint field of a task file's `[joint_field]`, the default without one.
fn joint_field_of(
    section: Option<&JointFieldSection>,
    network: &PmpNetwork,
    file: &Path,
) -> Result<JointField> {
    let mut joint = JointField::default();
    if let Some(j) = section {
        if let Some(v) = j.limit_margin {
            joint.limit_margin = v;
        }
        if let Some(v) = j.limit_gain {
            joint.limit_gain = v;
        }
        match (&j.rest_deg, j.rest_gain) {
            (Some(r), gain) => {
                joint.rest = Some(RestPosture {
                    posture: r.iter().map(|d| d.to_radians()).collect(),
                    gain: gain.unwrap_or(0.1),
                })
            }
            (None, Some(_)) => {
                return Err(bad(file, "joint_field: rest_gain needs rest_deg".into()));
            }
            (None, None) => {}
        }
        joint
            .validate(network)
            .map_err(|e| bad(file, e.to_string()))?;
    }
    Ok(joint)
}

/// The relaxation's parameters with a task file's `[time]`.
fn relax_params_of(section: Option<&TimeSection>, file: &Path) -> Result<RelaxParams> {
    let mut params = RelaxParams::default();
    if let Some(tm) = section {
        params.time_base = match &tm.neural {
            None => TimeBase::minimum_jerk(tm.tau_s),
            Some(n) => NeuralTbg::new(n.beta, n.gamma, n.xi0).map(TimeBase::Neural),
        }
        .map_err(|e| bad(file, format!("time: {e}")))?;
        if let Some(s) = tm.steps {
            params.steps = s;
        }
    }
    params
        .validate()
        .map_err(|e| bad(file, format!("time: {e}")))?;
    Ok(params)
}

fn effector_map(
    model: &std::sync::Arc<crate::kinematics::Model>,
    e: &EffectorSection,
    joints: &[String],
    file: &Path,
) -> Result<BodyMap> {
    let jn: Vec<&str> = joints.iter().map(String::as_str).collect();
    if e.body == "exact" {
        if e.points.is_empty() {
            return Err(Error::Invalid(
                "an exact body needs points = [\"...\"] (frames of the robot)".into(),
            ));
        }
        let pts: Vec<&str> = e.points.iter().map(String::as_str).collect();
        return Ok(BodyMap::Exact(Chain::new(
            model.clone(),
            &e.name,
            &jn,
            &pts,
        )?));
    }
    let schema = match e.body.strip_prefix("shipped:") {
        Some(name) => shipped::load(name)?,
        None => {
            let p = Path::new(&e.body);
            let p = if p.is_relative() {
                file.parent().unwrap_or(Path::new(".")).join(p)
            } else {
                p.to_path_buf()
            };
            Schema::load(&p)?
        }
    };
    if schema.meta.robot != model.name {
        return Err(Error::Invalid(format!(
            "effector '{}': the schema '{}' was learnt for robot '{}', not '{}'",
            e.name, e.body, schema.meta.robot, model.name
        )));
    }
    if !e.points.is_empty() && e.points != schema.points() {
        // The schema decides its points; a mismatch is the user's mistake worth naming.
        let mirrored = MirroredSchema::other_arm(schema.clone(), model)
            .map(|m| m.schema.points())
            .unwrap_or_default();
        if e.points != mirrored {
            return Err(Error::Invalid(format!(
                "points [{}] are not the schema's [{}]",
                e.points.join(", "),
                schema.points().join(", ")
            )));
        }
    }
    if schema.meta.joints == joints {
        return LearntMap::from_schema(&schema).map(BodyMap::Learnt);
    }
    if let Ok(m) = MirroredSchema::other_arm(schema.clone(), model)
        && m.joints == joints
    {
        return LearntMap::mirrored(&m).map(BodyMap::Learnt);
    }
    Err(Error::Invalid(format!(
        "the schema '{}' takes joints [{}], the segments give [{}]",
        e.body,
        schema.meta.joints.join(", "),
        joints.join(", ")
    )))
}
