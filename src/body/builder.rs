//! [`BodyBuilder`]: the robot, its chain or the iCub's arms, its points, how it knows itself,
//! and where reaches start.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::{Body, start};
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model, Side, TwoArms, builtin, urdf};
use crate::pmp::RelaxParams;
use crate::pmp::orientation;
use crate::pmp::preset::{self, Arms, ArmsAdmittance, Knowledge, Twin};
use crate::schema::eval::Box6;
use crate::schema::{Schema, shipped};

/// Where the robot's description comes from.
#[derive(Debug, Clone)]
pub(super) enum Source {
    /// A description already loaded, named by the caller.
    Model(Arc<Model>),
    /// One chain of a description already loaded.
    Chain(Chain),
    Builtin(String),
    Urdf {
        path: PathBuf,
        base: String,
        tips: Vec<String>,
    },
}

/// How the body knows itself.
#[derive(Debug, Clone)]
enum Knows {
    Exact,
    Shipped,
    File(PathBuf),
    Schema(Box<Schema>),
}

/// Builds a [`Body`]: the robot, its chain (or the iCub's arms) and points, how it knows itself,
/// and where reaches start.
#[derive(Debug, Clone)]
pub struct BodyBuilder {
    pub(super) source: Source,
    chain: Option<String>,
    points: Vec<String>,
    every_point: bool,
    /// The iCub's arms and whether the torso moves.
    arms: Option<(Arms, bool)>,
    knows: Knows,
    restarts: usize,
    seed: u64,
    start: Option<Vec<f64>>,
    /// Markers for pose goals on the first point, this far along its axes (m).
    markers: Option<f64>,
}

impl BodyBuilder {
    /// The chain to drive (default: the robot's first).
    pub fn chain(mut self, name: &str) -> Self {
        self.chain = Some(name.to_string());
        self
    }
    /// The points it reaches with (default: a schema's points, else the chain's first, or each
    /// arm's palm). A schema body must have learnt them; an exact one gives any frame.
    pub fn points(mut self, names: &[&str]) -> Self {
        self.points = names.iter().map(|s| s.to_string()).collect();
        self
    }
    /// An exact body gets every point its chain names, not only the first.
    pub fn every_chain_point(mut self) -> Self {
        self.every_point = true;
        self
    }
    /// The iCub's arms instead of a chain: one arm or both, each an effector over the torso and
    /// its arm; with both, the torso is shared (its torques add, its motion moves both hands).
    /// `torso: false` freezes it (its joints stay in the posture, unmoved). The points are each
    /// arm's palm unless [`BodyBuilder::points`] names others; a schema of one arm drives the
    /// other by the mirror rule.
    pub fn arms(mut self, arms: Arms, torso: bool) -> Self {
        self.arms = Some((arms, torso));
        self
    }
    /// Know the body by its description (exact kinematics; the default).
    pub fn exact(mut self) -> Self {
        self.knows = Knows::Exact;
        self
    }
    /// Know it by the schema shipped for this robot ([`shipped::default_for`]).
    pub fn shipped(mut self) -> Self {
        self.knows = Knows::Shipped;
        self
    }
    /// Know it by a schema file (either kind).
    pub fn schema_file(mut self, path: impl AsRef<Path>) -> Self {
        self.knows = Knows::File(path.as_ref().to_path_buf());
        self
    }
    /// Know it by a schema already loaded or learnt.
    pub fn schema(mut self, schema: Schema) -> Self {
        self.knows = Knows::Schema(Box::new(schema));
        self
    }
    /// Know it as `knowledge` says (exact, or a schema already loaded).
    pub fn knowledge(mut self, knowledge: &Knowledge) -> Self {
        self.knows = match knowledge {
            Knowledge::Exact => Knows::Exact,
            Knowledge::Schema(s) => Knows::Schema(s.clone()),
        };
        self
    }
    /// Imagined restarts tried while a goal is not reached (default 10).
    pub fn restarts(mut self, n: usize) -> Self {
        self.restarts = n;
        self
    }
    /// Seed of the restart postures (default 1).
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    /// Where reaches start (rad, or m for a prismatic joint; in [`Body::joint_names`] order),
    /// instead of [`start::default_start`]. Checked when the body is built: one value per joint,
    /// each within its limits.
    pub fn start(mut self, q: &[f64]) -> Self {
        self.start = Some(q.to_vec());
        self
    }

    /// Pose goals ([`Body::reach_pose`]) on the first point: markers `lever_m` along its frame's
    /// axes become points of the body (`<point>+x`, `+y`, `+z`). The description gets them; a
    /// schema must have learnt them among its points. 0.1 m weighs 1 mm of position like 0.57°.
    /// Such a body relaxes with 100 equilibrium substeps and reaches when every pulled point is
    /// within 0.5 mm ([`Body::set_relax_params`] changes both).
    pub fn pose_goals(mut self, lever_m: f64) -> Self {
        self.markers = Some(lever_m);
        self
    }

    /// Loads the description and the schema, checks that they fit, and builds the body: its
    /// PMP networks, start posture and imagined restart postures.
    pub fn build(self) -> Result<Body> {
        const MAX_RESTARTS: usize = 10_000;
        if self.restarts > MAX_RESTARTS {
            return Err(Error::Invalid(format!(
                "{} restarts: at most {MAX_RESTARTS}",
                self.restarts
            )));
        }
        let model: Arc<Model> = match &self.source {
            Source::Model(m) => m.clone(),
            Source::Chain(c) => c.model().clone(),
            Source::Builtin(name) => builtin::load(name)?,
            Source::Urdf { path, base, tips } => {
                let tips: Vec<&str> = tips.iter().map(String::as_str).collect();
                Arc::new(urdf::load_file(path, base, &tips)?)
            }
        };
        let knowledge = match &self.knows {
            Knows::Exact => Knowledge::Exact,
            Knows::Shipped => {
                let name = shipped::default_for(&model.name).ok_or_else(|| {
                    Error::Invalid(format!(
                        "no schema is shipped for robot '{}' (shipped: icub, staubli-tx90l); \
                         learn one with `bodyschema train` or use .exact()",
                        model.name
                    ))
                })?;
                Knowledge::Schema(Box::new(shipped::load(name)?))
            }
            Knows::File(p) => Knowledge::Schema(Box::new(Schema::load(p)?)),
            Knows::Schema(s) => Knowledge::Schema(s.clone()),
        };
        let (chain, twin) = match self.arms {
            Some(arms) => self.two_arms(&model, arms, &knowledge)?,
            None => self.one_chain(model.clone(), &knowledge)?,
        };
        let start = match &self.start {
            Some(q) => {
                twin.body.check_posture(q)?;
                q.clone()
            }
            None => start::default_start(&model, &twin.body),
        };
        let restarts = twin.body.random_postures(self.restarts, self.seed);
        let relax = if self.markers.is_some() {
            // Every pulled point within 0.5 mm puts the hand within about 0.6° over a 0.1 m
            // lever; turning the hand far takes more equilibrium substeps than moving it.
            RelaxParams {
                equilibrium_steps: 100,
                reach_tolerance_mm: 0.5,
                ..RelaxParams::default()
            }
        } else {
            RelaxParams::default()
        };
        let trusted = trusted_boxes(&knowledge, &model, &twin.body.points);
        let hand = |side| {
            model
                .arms
                .as_ref()
                .map_or(String::new(), |a: &TwoArms| a.arm(side).hand().to_string())
        };
        let hands = match self.arms {
            Some((Arms::Right, _)) => vec![hand(Side::Right)],
            Some((Arms::Left, _)) => vec![hand(Side::Left)],
            Some((Arms::Both, _)) => vec![hand(Side::Right), hand(Side::Left)],
            // The first point asked for, else the chain's main effector, though a schema may
            // list it after other points.
            None => {
                let first = self
                    .points
                    .first()
                    .cloned()
                    .or_else(|| chain.main_effector().map(String::from));
                vec![
                    first
                        .filter(|m| twin.body.points.contains(m))
                        .unwrap_or_else(|| twin.body.points[0].clone()),
                ]
            }
        };
        Ok(Body {
            source: self.source,
            chain,
            knowledge,
            twin,
            start,
            restarts,
            relax,
            trusted,
            hands,
            grip_mm: None,
            marker_lever_mm: self.markers.map(|m| m * 1e3),
        })
    }

    /// One chain of the robot, with the pose markers if asked for.
    fn one_chain(&self, mut model: Arc<Model>, knowledge: &Knowledge) -> Result<(Chain, Twin)> {
        // The chain given ([`Body::of_chain`]) with all its points, else the one named.
        let base = match (&self.source, &self.chain) {
            (Source::Chain(c), None) => c.clone(),
            (_, Some(name)) => Chain::named(model.clone(), name)?,
            (_, None) => {
                let first = model
                    .chains
                    .first()
                    .map(|c| c.name.clone())
                    .ok_or_else(|| {
                        Error::Invalid(format!("robot '{}' has no chain", model.name))
                    })?;
                Chain::named(model.clone(), &first)?
            }
        };
        let chain_name = base.name().to_string();
        let mut points_wanted = self.points.clone();
        if points_wanted.is_empty() && matches!(self.source, Source::Chain(_)) {
            points_wanted = base.point_names().map(String::from).collect();
        }
        if let Some(lever) = self.markers {
            let hand = match points_wanted.first() {
                Some(p) => p.clone(),
                None => {
                    let main = base
                        .main_effector()
                        .or_else(|| base.point_names().next())
                        .expect("a chain has a point")
                        .to_string();
                    match knowledge {
                        Knowledge::Schema(s) if !s.points().contains(&main) => {
                            s.points()[0].clone()
                        }
                        _ => main,
                    }
                }
            };
            model = Arc::new(model.with_markers(&hand, lever)?);
            points_wanted = std::iter::once(hand.clone())
                .chain(orientation::marker_names(&hand))
                .collect();
            if let Knowledge::Schema(s) = knowledge {
                if let Some(learnt) = s.meta.training.pose_markers_m
                    && (learnt - lever).abs() > 1e-9
                {
                    return Err(Error::Invalid(format!(
                        "pose goals: markers {lever} m from the hand, but the schema learnt them \
                         {learnt} m away (its training record's pose_markers_m): use that lever"
                    )));
                }
                let have = s.points();
                if let Some(m) = points_wanted.iter().find(|p| !have.contains(p)) {
                    return Err(Error::Invalid(format!(
                        "pose goals: the schema has no point '{m}' (its points: {}); learn it \
                         with the hand's markers among its points, or use the exact body",
                        have.join(", ")
                    )));
                }
            }
        }
        let joints: Vec<&str> = base.joint_names().collect();
        let base_points: Vec<&str> = base.point_names().collect();
        let chain = Chain::new(model, &chain_name, &joints, &base_points)?;
        let points: Vec<String> = match (knowledge, points_wanted.is_empty()) {
            (_, false) => points_wanted,
            (Knowledge::Schema(s), true) => s.points(),
            (Knowledge::Exact, true) => {
                let n = if self.every_point { usize::MAX } else { 1 };
                chain.point_names().take(n).map(String::from).collect()
            }
        };
        let pts: Vec<&str> = points.iter().map(String::as_str).collect();
        let chain = chain.with_points(&pts)?;
        let twin = preset::chain_twin(&chain, knowledge)?.within_training_ranges(knowledge)?;
        Ok((chain, twin))
    }

    /// The robot's two arms over its torso ([`preset::two_arms_twin`]), and the chain of the
    /// same joints and points (the description).
    fn two_arms(
        &self,
        model: &Arc<Model>,
        (arms, torso): (Arms, bool),
        knowledge: &Knowledge,
    ) -> Result<(Chain, Twin)> {
        model
            .two_arms()
            .map_err(|e| Error::Invalid(format!("arms: {e}")))?;
        if let Some(c) = &self.chain {
            return Err(Error::Invalid(format!(
                "arms and chain '{c}' both choose what moves: give one"
            )));
        }
        if self.markers.is_some() {
            return Err(Error::Invalid(
                "pose goals take one chain (e.g. right_arm_torso), not the arms preset".into(),
            ));
        }
        let pts: Vec<&str> = self.points.iter().map(String::as_str).collect();
        let twin = preset::two_arms_twin(
            model,
            arms,
            knowledge,
            ArmsAdmittance::default(),
            torso,
            &pts,
        )?;
        // A schema gives the points it learnt: each one asked for must be among them.
        if let Some(p) = self.points.iter().find(|p| !twin.body.points.contains(p)) {
            return Err(Error::Invalid(format!(
                "the body does not give the point '{p}' (its points: {}); use the exact body or \
                 a schema learnt with the points {},{p}",
                twin.body.points.join(", "),
                twin.body.points.join(",")
            )));
        }
        let name = match arms {
            Arms::Right => "right_arm_torso",
            Arms::Left => "left_arm_torso",
            Arms::Both => "both_arms_torso",
        };
        let joints: Vec<&str> = twin.body.joints.iter().map(String::as_str).collect();
        let points: Vec<&str> = twin.body.points.iter().map(String::as_str).collect();
        let chain = Chain::new(model.clone(), name, &joints, &points)?;
        Ok((chain, twin))
    }
}

/// Where each point's body model is trusted (mm): none for the exact body; for a schema, its
/// training box, and on a robot with two arms the other arm's by the mirror rule
/// ([`crate::schema::eval::arm_boxes_mm`]).
fn trusted_boxes(knowledge: &Knowledge, model: &Model, points: &[String]) -> Vec<Option<Box6>> {
    let Knowledge::Schema(s) = knowledge else {
        return vec![None; points.len()];
    };
    let own = crate::schema::eval::training_box_mm(s);
    let (right, left) = match &model.arms {
        Some(arms) => crate::schema::eval::arm_boxes_mm(s, arms),
        None => (own, own),
    };
    points
        .iter()
        .map(|p| match model.side_of_frame(p) {
            Some(Side::Right) => right,
            Some(Side::Left) => left,
            None => own,
        })
        .collect()
}

impl BodyBuilder {
    pub(super) fn new(source: Source) -> BodyBuilder {
        BodyBuilder {
            source,
            chain: None,
            points: Vec::new(),
            every_point: false,
            arms: None,
            knows: Knows::Exact,
            restarts: 10,
            seed: 1,
            start: None,
            markers: None,
        }
    }
}
