//! The learnt body on `/tf`: where the body model the node runs puts its frames, beside the
//! nominal ones that `robot_state_publisher` broadcasts, under a prefix (`learnt/` by default).
//!
//! The tree: the nominal root frame `BASE` → `PREFIX BASE` (identity, in every message, so a
//! late listener needs no `/tf_static`) → `PREFIX FRAME` for each learnt frame, each given
//! relative to `PREFIX BASE`. What each frame is depends on what the model can say:
//!
//! - a body known exactly: the description's frames (the links the driven chain carries and
//!   the body's points), at the joint state;
//! - a kinematic-chain schema: each of those frames where the learnt chain carries it, its
//!   pose at q = 0 (from the description) moved by the learnt motion of the joints before it;
//!   each point at its learnt position, turned as its learnt link;
//! - any other schema (an MLP, a hybrid, a schema for the other arm): positions only, so only
//!   the body's points, with the root frame's orientation (the identity rotation).

use std::collections::HashSet;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::msg::{Header, Quaternion, Time, Transform, TransformStamped, Vector3 as Vec3};
use crate::body::Body;
use crate::error::{Error, Result};
use crate::kinematics::Model;
use crate::schema::{ChainSchema, ChainSchemaWorkspace, SchemaMap};

/// The prefix of the learnt frames unless the user picks another.
pub const DEFAULT_PREFIX: &str = "learnt/";

/// Checks a prefix for the learnt frames: not empty (the learnt frames would take the nominal
/// ones' names), no leading `/` (tf2 frame ids have none), no whitespace or control character.
pub fn check_prefix(prefix: &str) -> Result<()> {
    let bad = |why: &str| {
        Err(Error::Invalid(format!(
            "--tf-prefix '{}': {why}",
            crate::logs::clip(prefix)
        )))
    };
    if prefix.is_empty() {
        return bad("empty: the learnt frames would take the nominal frames' names");
    }
    if prefix.starts_with('/') {
        return bad("a tf2 frame id does not start with '/'");
    }
    if prefix.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return bad("a frame id has no whitespace or control characters");
    }
    Ok(())
}

/// How the body model places its frames.
enum Mode {
    /// The description: every frame at the joint state.
    Exact,
    /// A chain schema: frames at q = 0 moved by the learnt links.
    Chain {
        schema: Box<ChainSchema>,
        ws: ChainSchemaWorkspace,
        /// Body joint index of each schema input.
        inputs: Vec<usize>,
        /// Metres per schema length unit.
        scale: f64,
    },
    /// Positions only: the body's points.
    Points,
}

/// One published frame.
struct Entry {
    child: String,
    /// The description's frame (model index).
    frame: Option<usize>,
    /// The body's point (index in [`Body::point_names`]).
    point: Option<usize>,
    /// A chain schema's units that carry it, and its pose at q = 0 (m).
    carried: Option<(usize, Isometry3<f64>)>,
}

/// The learnt frames of one body, computed per joint state.
pub struct LearntFrames {
    base: String,
    root: String,
    mode: Mode,
    entries: Vec<Entry>,
    /// The description's posture (model order), the body's joints set per call.
    posture: Vec<f64>,
    poses: Vec<Isometry3<f64>>,
}

impl LearntFrames {
    /// The frames `body`'s model can say, under `prefix`, relative to `PREFIX base`, which
    /// hangs from the nominal `base` (the robot's root frame).
    pub fn new(body: &Body, base: &str, prefix: &str) -> Result<LearntFrames> {
        check_prefix(prefix)?;
        let chain = body.chain();
        let model: &Model = chain.model();
        let joints: Vec<usize> = chain.joint_indices().to_vec();
        let mode = match body.schema() {
            None => Mode::Exact,
            Some(s) => match (&s.map, chain_inputs(body, &s.meta.joints)) {
                (SchemaMap::Chain(c), Some(inputs)) if s.meta.input_unit == "rad" => {
                    match s.meta.output_unit.as_str() {
                        "m" => chain_mode(c, inputs, 1.0),
                        "mm" => chain_mode(c, inputs, 1e-3),
                        _ => Mode::Points,
                    }
                }
                _ => Mode::Points,
            },
        };
        // Frames the driven chain carries alone: every moving joint above them is one of its
        // joints (a frame also moved by a joint the body does not drive is left out).
        let driven: HashSet<usize> = joints.iter().copied().collect();
        let carried_alone = |parent: Option<usize>| {
            let mut cur = parent;
            let mut any = false;
            while let Some(j) = cur {
                if !driven.contains(&j) {
                    return false;
                }
                any = true;
                cur = model.joints[j].parent;
            }
            any
        };
        let mut posture = model.home();
        let mut poses = vec![Isometry3::identity(); model.joints.len()];
        // The description at the schema's q = 0, where a chain schema's links start.
        let schema_joints: Vec<usize> = match &mode {
            Mode::Chain { inputs, .. } => inputs.iter().map(|&i| joints[i]).collect(),
            _ => Vec::new(),
        };
        for &j in &schema_joints {
            posture[j] = 0.0;
        }
        model.forward_joints(&posture, &mut poses);
        let carried = |f: usize| -> (usize, Isometry3<f64>) {
            let parent = model.frames[f].parent;
            let k = schema_joints
                .iter()
                .rposition(|&j| model.is_ancestor(j, parent))
                .map_or(0, |i| i + 1);
            (k, model.frame_pose(f, &poses))
        };
        let points = body.point_names();
        let mut entries = Vec::new();
        let mut named = HashSet::new();
        for (p, name) in points.iter().enumerate() {
            let frame = model.frame_index(name).ok();
            if !named.insert(name.to_string()) {
                continue;
            }
            entries.push(Entry {
                child: format!("{prefix}{name}"),
                frame,
                point: Some(p),
                carried: match &mode {
                    Mode::Chain { .. } => frame.map(carried),
                    _ => None,
                },
            });
        }
        if !matches!(mode, Mode::Points) {
            for (f, fr) in model.frames.iter().enumerate() {
                if fr.name == base || !carried_alone(fr.parent) || named.contains(&fr.name) {
                    continue;
                }
                named.insert(fr.name.clone());
                entries.push(Entry {
                    child: format!("{prefix}{}", fr.name),
                    frame: Some(f),
                    point: None,
                    carried: match &mode {
                        Mode::Chain { .. } => Some(carried(f)),
                        _ => None,
                    },
                });
            }
        }
        Ok(LearntFrames {
            base: base.to_string(),
            root: format!("{prefix}{base}"),
            mode,
            entries,
            posture: model.home(),
            poses,
        })
    }

    /// The child frame ids published, in order, the learnt root first.
    pub fn frame_ids(&self) -> Vec<&str> {
        std::iter::once(self.root.as_str())
            .chain(self.entries.iter().map(|e| e.child.as_str()))
            .collect()
    }

    /// The transforms at posture `q` (the body's joint order), stamped `stamp`: the learnt root
    /// on the nominal one, then every learnt frame on the learnt root.
    pub fn at(&mut self, body: &Body, q: &[f64], stamp: Time) -> Result<Vec<TransformStamped>> {
        let fk = body.fk(q)?;
        let chain = body.chain();
        let model = chain.model();
        for (&j, &v) in chain.joint_indices().iter().zip(q) {
            self.posture[j] = v;
        }
        model.forward_joints(&self.posture, &mut self.poses);
        let motions = match &mut self.mode {
            Mode::Chain {
                schema,
                ws,
                inputs,
                scale,
            } => {
                let qs: Vec<f64> = inputs.iter().map(|&i| q[i]).collect();
                let mut m = schema.link_motions(ws, &qs);
                for x in &mut m {
                    x.translation.vector *= *scale;
                }
                m
            }
            _ => Vec::new(),
        };
        let mut out = Vec::with_capacity(self.entries.len() + 1);
        out.push(stamped(
            stamp,
            &self.base,
            &self.root,
            &Isometry3::identity(),
        ));
        for e in &self.entries {
            let mut iso = match (&self.mode, e.carried, e.frame) {
                (Mode::Exact, _, Some(f)) => model.frame_pose(f, &self.poses),
                (Mode::Chain { .. }, Some((k, at0)), _) => motions[k] * at0,
                _ => Isometry3::identity(),
            };
            if let Some(p) = e.point {
                iso.translation = Translation3::from(Vector3::from(fk[p]));
            }
            out.push(stamped(stamp, &self.root, &e.child, &iso));
        }
        Ok(out)
    }
}

fn chain_mode(c: &ChainSchema, inputs: Vec<usize>, scale: f64) -> Mode {
    Mode::Chain {
        ws: c.workspace(),
        schema: Box::new(c.clone()),
        inputs,
        scale,
    }
}

/// The body joint of each of a schema's inputs, where the body drives them all and the
/// schema's points are the body's own (not another arm's by the mirror rule).
fn chain_inputs(body: &Body, schema_joints: &[String]) -> Option<Vec<usize>> {
    let names = body.joint_names();
    let own = body.schema().is_some_and(|s| {
        body.point_names()
            .iter()
            .all(|p| s.points().iter().any(|x| x == p))
    });
    if !own {
        return None;
    }
    schema_joints
        .iter()
        .map(|j| names.iter().position(|n| n == j))
        .collect()
}

fn stamped(stamp: Time, parent: &str, child: &str, iso: &Isometry3<f64>) -> TransformStamped {
    let t = iso.translation.vector;
    let r: &UnitQuaternion<f64> = &iso.rotation;
    TransformStamped {
        header: Header {
            stamp,
            frame_id: parent.to_string(),
        },
        child_frame_id: child.to_string(),
        transform: Transform {
            translation: Vec3 {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            rotation: Quaternion {
                x: r.i,
                y: r.j,
                z: r.k,
                w: r.w,
            },
        },
    }
}

/// The learnt frames and the `/tf` publisher they go out on.
pub(super) struct Broadcaster {
    frames: LearntFrames,
    publisher: ros2_client::Publisher<super::msg::TfMessage>,
}

impl Broadcaster {
    /// The publisher on `/tf` (tf2_msgs/TFMessage; QoS as tf2_ros's broadcaster: reliable,
    /// volatile, keep last 100) of `body`'s learnt frames.
    pub(super) fn new(
        node: &mut ros2_client::Node,
        body: &Body,
        base: &str,
        prefix: &str,
    ) -> Result<Broadcaster> {
        use ros2_client::qos::{Durability, History, WhenFull};
        let frames = LearntFrames::new(body, base, prefix)?;
        let qos = ros2_client::QosProfile::publisher_default()
            .reliability_reliable(WhenFull::Wait(std::time::Duration::from_millis(100)))
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth: 100 });
        let name = ros2_client::Name::new("/", "tf").map_err(|e| super::dds("topic name", e))?;
        let topic = node
            .create_topic(
                &name,
                ros2_client::MessageTypeName::new("tf2_msgs", "TFMessage"),
                &qos,
            )
            .map_err(|e| super::dds("tf", e))?;
        let publisher = node
            .create_publisher(&topic, None)
            .map_err(|e| super::dds("tf", e))?;
        Ok(Broadcaster { frames, publisher })
    }

    /// The frames' names, the learnt root first.
    pub(super) fn frame_ids(&self) -> Vec<&str> {
        self.frames.frame_ids()
    }

    /// Publishes the learnt frames at posture `q`, stamped as the joint state that gave it (now,
    /// where that stamp is zero); the error says why not.
    pub(super) fn send(
        &mut self,
        body: &Body,
        q: &[f64],
        stamp: Time,
    ) -> std::result::Result<(), String> {
        let stamp = if stamp == Time::ZERO {
            Time::now()
        } else {
            stamp
        };
        let transforms = self.frames.at(body, q, stamp).map_err(|e| e.to_string())?;
        self.publisher
            .publish(super::msg::TfMessage { transforms })
            .map_err(|e| crate::logs::clip(&format!("{e:?}")).into_owned())
    }
}
