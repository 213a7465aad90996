//! [`BodyBuilder`]: the robot, its chain or its arms, its points, how it knows itself, and where
//! reaches start: a [`BodySpec`] and what data cannot say (a description or a schema already in
//! memory).

use std::path::Path;
use std::sync::Arc;

use super::spec::{ArmsSpec, BodySpec, Knows};
use super::{Body, start};
use crate::error::{Error, Result};
use crate::io::trajectory::RobotSource;
use crate::kinematics::{Chain, Model, Side, TwoArms, builtin, urdf};
use crate::pmp::RelaxParams;
use crate::pmp::orientation;
use crate::pmp::preset::{self, Arms, ArmsAdmittance, Knowledge, Twin};
use crate::schema::eval::Box6;
use crate::schema::{Schema, shipped};

/// A description given in memory instead of [`BodySpec::robot`].
#[derive(Debug, Clone)]
pub(super) enum Given {
    /// A description already loaded, named by the caller.
    Model(Arc<Model>),
    /// One chain of a description already loaded.
    Chain(Chain),
}

/// Builds a [`Body`] from a [`BodySpec`]: the robot, its chain (or its arms) and points, how it
/// knows itself, and where reaches start. Each method sets one field of the spec.
#[derive(Debug, Clone)]
pub struct BodyBuilder {
    spec: BodySpec,
    /// The description, where it is in memory rather than named by the spec.
    given: Option<Given>,
    /// A schema already loaded or learnt, which replaces the spec's [`Knows`].
    schema: Option<Box<Schema>>,
}

impl BodyBuilder {
    /// The builder of `spec`.
    pub fn of_spec(spec: BodySpec) -> BodyBuilder {
        BodyBuilder {
            spec,
            given: None,
            schema: None,
        }
    }
    pub(super) fn given(given: Given) -> BodyBuilder {
        BodyBuilder {
            given: Some(given),
            ..BodyBuilder::of_spec(BodySpec::new(None))
        }
    }
    /// The same builder on a description already loaded (a URDF read from elsewhere than a
    /// file), in place of the spec's robot; the spec's other choices stand.
    pub fn with_model(mut self, model: Arc<Model>) -> Self {
        self.spec.robot = None;
        self.given = Some(Given::Model(model));
        self
    }
    /// The spec as it stands (a schema or description given in memory aside).
    pub fn spec(&self) -> &BodySpec {
        &self.spec
    }

    /// The chain to drive (default: the robot's first).
    pub fn chain(mut self, name: &str) -> Self {
        self.spec.chain = Some(name.to_string());
        self
    }
    /// The points it reaches with (default: a schema's points, else the chain's first, or each
    /// arm's palm). A schema body must have learnt them; an exact one gives any frame.
    pub fn points(mut self, names: &[&str]) -> Self {
        self.spec.points = names.iter().map(|s| s.to_string()).collect();
        self
    }
    /// An exact body gets every point its chain names, not only the first.
    pub fn every_chain_point(mut self) -> Self {
        self.spec.every_chain_point = true;
        self
    }
    /// The robot's arms instead of a chain (its robot file's `[arms]`, the iCub's): one arm or
    /// both, each an effector over the torso and its arm; with both, the torso is shared (its
    /// torques add, its motion moves both hands). `torso: false` freezes it (its joints stay in
    /// the posture, unmoved). The points are each arm's palm unless [`BodyBuilder::points`]
    /// names others; a schema of one arm drives the other by the mirror rule.
    pub fn arms(mut self, arms: Arms, torso: bool) -> Self {
        self.spec.arms = Some(ArmsSpec { arms, torso });
        self
    }
    /// Know the body as `knows` says.
    pub fn knows(mut self, knows: Knows) -> Self {
        self.spec.knows = knows;
        self.schema = None;
        self
    }
    /// Know the body by its description (exact kinematics; the default).
    pub fn exact(self) -> Self {
        self.knows(Knows::Exact)
    }
    /// Know it by the schema shipped for this robot ([`shipped::default_for`]).
    pub fn shipped(self) -> Self {
        self.knows(Knows::Shipped)
    }
    /// Know it by a schema file (either kind).
    pub fn schema_file(self, path: impl AsRef<Path>) -> Self {
        self.knows(Knows::SchemaFile(path.as_ref().to_path_buf()))
    }
    /// Know it by a schema already loaded or learnt.
    pub fn schema(mut self, schema: Schema) -> Self {
        self.schema = Some(Box::new(schema));
        self
    }
    /// Know it as `knowledge` says (exact, or a schema already loaded).
    pub fn knowledge(self, knowledge: &Knowledge) -> Self {
        match knowledge {
            Knowledge::Exact => self.exact(),
            Knowledge::Schema(s) => self.schema((**s).clone()),
        }
    }
    /// Imagined restarts tried while a goal is not reached (default 10).
    pub fn restarts(mut self, n: usize) -> Self {
        self.spec.restarts = n;
        self
    }
    /// Seed of the restart postures (default 1).
    pub fn seed(mut self, seed: u64) -> Self {
        self.spec.seed = seed;
        self
    }
    /// Where reaches start (rad, or m for a prismatic joint; in [`Body::joint_names`] order),
    /// instead of [`start::default_start`]. Checked when the body is built: one value per joint,
    /// each within its limits.
    pub fn start(mut self, q: &[f64]) -> Self {
        self.spec.start_rad = Some(q.to_vec());
        self
    }

    /// Pose goals ([`Body::reach_pose`]) on the first point: markers `lever_m` along its frame's
    /// axes become points of the body (`<point>+x`, `+y`, `+z`). The description gets them; a
    /// schema must have learnt them among its points. 0.1 m weighs 1 mm of position like 0.57°.
    /// Such a body relaxes with 100 equilibrium substeps and reaches when every pulled point is
    /// within 0.5 mm ([`Body::set_relax_params`] changes both).
    pub fn pose_goals(mut self, lever_m: f64) -> Self {
        self.spec.pose_goals_m = Some(lever_m);
        self
    }

    /// The description: the one given in memory, else the robot the spec names.
    fn model(&self) -> Result<Arc<Model>> {
        match (&self.given, &self.spec.robot) {
            (Some(Given::Model(m)), _) => Ok(m.clone()),
            (Some(Given::Chain(c)), _) => Ok(c.model().clone()),
            (None, Some(robot)) => load_robot(robot),
            (None, None) => Err(Error::Invalid(
                "a body needs a robot: a built-in name or a URDF file with its base and tip".into(),
            )),
        }
    }

    /// How the body knows itself, and the chain a shipped schema picks where none is named.
    fn knowledge_of(&self, model: &Model) -> Result<(Knowledge, Option<String>)> {
        if let Some(s) = &self.schema {
            return Ok((Knowledge::Schema(s.clone()), None));
        }
        let shipped_for = |name: &str| -> Result<Option<Schema>> {
            shipped::default_for(name).map(shipped::load).transpose()
        };
        Ok(match &self.spec.knows {
            Knows::Exact => (Knowledge::Exact, None),
            Knows::Shipped => {
                let s = shipped_for(&model.name)?.ok_or_else(|| {
                    Error::Invalid(format!(
                        "no schema is shipped for robot '{}' (shipped: icub, staubli-tx90l); \
                         learn one with `bodyschema train` or use .exact()",
                        model.name
                    ))
                })?;
                (Knowledge::Schema(Box::new(s)), None)
            }
            Knows::ShippedOrExact => {
                let found = match self.spec.builtin_name() {
                    Some(name) => shipped_for(name)?,
                    None => None,
                };
                match found {
                    Some(s) if self.spec.arms.is_some() => (Knowledge::Schema(Box::new(s)), None),
                    Some(s) if self.spec.chain.as_ref().is_none_or(|c| *c == s.meta.chain) => {
                        let chain = s.meta.chain.clone();
                        (Knowledge::Schema(Box::new(s)), Some(chain))
                    }
                    _ => (Knowledge::Exact, None),
                }
            }
            Knows::SchemaFile(p) => (Knowledge::Schema(Box::new(Schema::load(p)?)), None),
        })
    }

    /// The same builder with its description and schema read into memory, so that building it
    /// again, or a variant of it (another arm, the torso frozen), reads no file. Bodies built
    /// from it name the same robot.
    pub fn resolved(mut self) -> Result<BodyBuilder> {
        let model = self.model()?;
        let (knowledge, shipped_chain) = self.knowledge_of(&model)?;
        if self.spec.chain.is_none() {
            self.spec.chain = shipped_chain;
        }
        self.schema = match knowledge {
            Knowledge::Schema(s) => Some(s),
            Knowledge::Exact => {
                self.spec.knows = Knows::Exact;
                None
            }
        };
        if self.given.is_none() {
            self.given = Some(Given::Model(model));
        }
        Ok(self)
    }

    /// Loads the description and the schema, checks that they fit, and builds the body: its
    /// PMP networks, start posture and imagined restart postures.
    pub fn build(self) -> Result<Body> {
        const MAX_RESTARTS: usize = 10_000;
        let spec = &self.spec;
        if spec.restarts > MAX_RESTARTS {
            return Err(Error::Invalid(format!(
                "{} restarts: at most {MAX_RESTARTS}",
                spec.restarts
            )));
        }
        let model = self.model()?;
        let (knowledge, shipped_chain) = self.knowledge_of(&model)?;
        let chain_name = spec.chain.clone().or(shipped_chain);
        let (chain, twin) = match spec.arms {
            Some(arms) => self.two_arms(&model, arms, &knowledge)?,
            None => self.one_chain(model.clone(), chain_name.as_deref(), &knowledge)?,
        };
        let start = match &spec.start_rad {
            Some(q) => {
                twin.body.check_posture(q)?;
                q.clone()
            }
            None => start::default_start(&model, &twin.body),
        };
        let restarts = twin.body.random_postures(spec.restarts, spec.seed);
        let relax = if spec.pose_goals_m.is_some() {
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
        let hands = self.hands(&model, &chain, &twin);
        let marker_lever_mm = spec.pose_goals_m.map(|m| m * 1e3);
        let marker_frame = marker_lever_mm
            .map(|lever| marker_frame(&knowledge, &twin, &hands[0], &start, lever))
            .transpose()?;
        let posterior = super::sureness::posterior_of(&knowledge, &chain)?;
        Ok(Body {
            robot: spec.robot.clone(),
            chain,
            knowledge,
            twin,
            start,
            restarts,
            relax,
            trusted,
            hands,
            grip_mm: None,
            marker_lever_mm,
            marker_frame,
            pose_tolerance: super::PoseTolerance::default(),
            pose_rest: None,
            posterior,
        })
    }

    /// The points a goal pulls by default: each arm's hand, else the first point asked for,
    /// else the chain's main effector, though a schema may list it after other points.
    fn hands(&self, model: &Model, chain: &Chain, twin: &Twin) -> Vec<String> {
        let hand = |side| {
            model
                .arms
                .as_ref()
                .map_or(String::new(), |a: &TwoArms| a.arm(side).hand().to_string())
        };
        match self.spec.arms.map(|a| a.arms) {
            Some(Arms::Right) => vec![hand(Side::Right)],
            Some(Arms::Left) => vec![hand(Side::Left)],
            Some(Arms::Both) => vec![hand(Side::Right), hand(Side::Left)],
            None => {
                let first = self
                    .spec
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
        }
    }

    /// One chain of the robot (`name`, else the one given, else the robot's first), with the
    /// pose markers if asked for.
    fn one_chain(
        &self,
        mut model: Arc<Model>,
        name: Option<&str>,
        knowledge: &Knowledge,
    ) -> Result<(Chain, Twin)> {
        let base = match (&self.given, name) {
            (Some(Given::Chain(c)), None) => c.clone(),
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
        let mut points_wanted = self.spec.points.clone();
        if points_wanted.is_empty() && matches!(self.given, Some(Given::Chain(_))) {
            points_wanted = base.point_names().map(String::from).collect();
        }
        if let Some(lever) = self.spec.pose_goals_m {
            let hand = pose_hand(&base, points_wanted.first(), knowledge);
            model = Arc::new(model.with_markers(&hand, lever)?);
            points_wanted = std::iter::once(hand.clone())
                .chain(orientation::marker_names(&hand))
                .collect();
            if let Knowledge::Schema(s) = knowledge {
                check_pose_schema(s, lever, &points_wanted)?;
            }
        }
        let joints: Vec<&str> = base.joint_names().collect();
        let base_points: Vec<&str> = base.point_names().collect();
        let chain = Chain::new(model, &chain_name, &joints, &base_points)?;
        let points: Vec<String> = match (knowledge, points_wanted.is_empty()) {
            (_, false) => points_wanted,
            (Knowledge::Schema(s), true) => s.points(),
            (Knowledge::Exact, true) => {
                let n = if self.spec.every_chain_point {
                    usize::MAX
                } else {
                    1
                };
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
        ArmsSpec { arms, torso }: ArmsSpec,
        knowledge: &Knowledge,
    ) -> Result<(Chain, Twin)> {
        model
            .two_arms()
            .map_err(|e| Error::Invalid(format!("arms: {e}")))?;
        if let Some(c) = &self.spec.chain {
            return Err(Error::Invalid(format!(
                "arms and chain '{c}' both choose what moves: give one"
            )));
        }
        if self.spec.pose_goals_m.is_some() {
            return Err(Error::Invalid(
                "pose goals take one chain (e.g. right_arm_torso), not the arms preset".into(),
            ));
        }
        let asked = &self.spec.points;
        let pts: Vec<&str> = asked.iter().map(String::as_str).collect();
        let twin = preset::two_arms_twin(
            model,
            arms,
            knowledge,
            ArmsAdmittance::default(),
            torso,
            &pts,
        )?;
        // A schema gives the points it learnt: each one asked for must be among them.
        if let Some(p) = asked.iter().find(|p| !twin.body.points.contains(p)) {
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

/// The description a spec's robot names: a built-in robot, or a URDF file's chains.
pub fn load_robot(robot: &RobotSource) -> Result<Arc<Model>> {
    match robot {
        RobotSource::Builtin { builtin: name } => builtin::load(name),
        RobotSource::Urdf {
            urdf: path,
            base,
            tips,
        } => {
            let tips: Vec<&str> = tips.iter().map(String::as_str).collect();
            Ok(Arc::new(urdf::load_file(Path::new(path), base, &tips)?))
        }
    }
}

/// The point a pose goal turns: the first asked for, else the chain's main effector (its first
/// point), or a schema's first point where the schema did not learn that one.
fn pose_hand(base: &Chain, asked: Option<&String>, knowledge: &Knowledge) -> String {
    if let Some(p) = asked {
        return p.clone();
    }
    let main = base
        .main_effector()
        .or_else(|| base.point_names().next())
        .expect("a chain has a point")
        .to_string();
    match knowledge {
        Knowledge::Schema(s) if !s.points().contains(&main) => s.points()[0].clone(),
        _ => main,
    }
}

/// A schema for pose goals learnt the markers `points` at the lever asked for.
fn check_pose_schema(s: &Schema, lever: f64, points: &[String]) -> Result<()> {
    if let Some(learnt) = s.meta.training.pose_markers_m
        && (learnt - lever).abs() > 1e-9
    {
        return Err(Error::Invalid(format!(
            "pose goals: markers {lever} m from the hand, but the schema learnt them {learnt} m \
             away (its training record's pose_markers_m): use that lever"
        )));
    }
    let have = s.points();
    if let Some(m) = points.iter().find(|p| !have.contains(p)) {
        return Err(Error::Invalid(format!(
            "pose goals: the schema has no point '{m}' (its points: {}); learn it with the \
             hand's markers among its points, or use the exact body",
            have.join(", ")
        )));
    }
    Ok(())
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

/// Where the body model holds the hand's markers: `lever` (mm) along the hand's axes for the
/// description, as a schema holds them (seen at `start`) for a learnt body.
fn marker_frame(
    knowledge: &Knowledge,
    twin: &Twin,
    hand: &str,
    start: &[f64],
    lever: f64,
) -> Result<crate::pmp::orientation::MarkerFrame> {
    use crate::pmp::orientation::MarkerFrame;
    if matches!(knowledge, Knowledge::Exact) {
        return Ok(MarkerFrame::ideal(lever));
    }
    let net = &twin.body;
    let mut ws = net.workspace();
    net.positions(&mut ws, start)?;
    let at = |name: &str| -> Result<[f64; 3]> {
        let i = 3 * net.point_index(name)?;
        Ok([ws.x[i], ws.x[i + 1], ws.x[i + 2]])
    };
    let [mx, my, mz] = orientation::marker_names(hand);
    MarkerFrame::seen(at(hand)?, [at(&mx)?, at(&my)?, at(&mz)?]).ok_or_else(|| {
        Error::Invalid(format!(
            "pose goals: the schema's markers on '{hand}' do not span a frame (coincident, or in \
             line with the hand)"
        ))
    })
}
