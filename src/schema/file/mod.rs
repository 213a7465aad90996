//! The schema file: a learnt body in safetensors, with metadata saying what it means. Three kinds
//! share the file's metadata and differ in `format` and tensors.
//!
//! Common metadata (`__metadata__`, strings): `format`, `robot`, `chain`, `joints` (JSON list,
//! input order), `outputs` (JSON list), `units` (JSON), `training` (JSON), `crate_version`.
//!
//! - The paper's MLP, `format` = [`FORMAT`]. Tensors (f64, little-endian): `layer{i}.weight`
//!   (`units × inputs`), `layer{i}.bias`, `input.offset`, `input.scale`, `output.offset`,
//!   `output.scale`; metadata `activations` (JSON list), `layers` (JSON list of sizes). Extra
//!   tensors (a training checkpoint's state) may follow under other names.
//! - The kinematic-chain schema, `format` = [`CHAIN_FORMAT`]. Tensors (f64): `joint.axis`
//!   (`joints × 3`, unit vectors), `joint.point` (`joints × 3`, m; zero for a prismatic joint),
//!   `effector.point` (`points × 3`, m); metadata `chain_schema` (JSON: `joint_kinds`, a list of
//!   `revolute`/`prismatic`, and `moved_by`, the leading joints carrying each point).
//! - The hybrid schema, `format` = [`HYBRID_FORMAT`]: the chain schema's tensors and metadata,
//!   plus its residual MLP's under names prefixed `residual.`.

use std::collections::HashMap;
use std::path::Path;

use safetensors::{Dtype, tensor::TensorView};
use serde::{Deserialize, Serialize};

use super::chain::{ChainSchema, EffectorUnit, JointUnit, UnitKind};
use super::hybrid::HybridSchema;
use super::mlp::{Activation, JointEncoding, Layer, Network, Scaling, encoded_width};
use crate::error::{Error, Result};
use crate::kinematics::Chain;

mod read;
mod write;

use self::read::read_schema_file;
use self::write::{chain_tensors, json, mlp_tensors};

/// `format` of the paper's MLP schema.
pub const FORMAT: &str = "bodyschema-schema/1";
/// `format` of the kinematic-chain schema.
pub const CHAIN_FORMAT: &str = "bodyschema-chain-schema/1";
/// `format` of the hybrid schema.
pub const HYBRID_FORMAT: &str = "bodyschema-hybrid-schema/1";

/// The kinds of learnt body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SchemaKind {
    /// The paper's multilayer perceptron.
    Mlp,
    /// The kinematic-chain schema (SPEC §9).
    Chain,
    /// A chain schema plus an MLP of its residual.
    Hybrid,
}

impl SchemaKind {
    /// The kind named `s`: `chain`, `mlp` or `hybrid`.
    pub fn parse(s: &str) -> Result<SchemaKind> {
        match s {
            "mlp" => Ok(SchemaKind::Mlp),
            "chain" => Ok(SchemaKind::Chain),
            "hybrid" => Ok(SchemaKind::Hybrid),
            _ => Err(Error::Invalid(format!(
                "schema kind '{s}' is not one of chain, mlp, hybrid"
            ))),
        }
    }

    /// Its short name, as `parse` reads it: `mlp`, `chain` or `hybrid`.
    pub fn name(self) -> &'static str {
        match self {
            SchemaKind::Mlp => "mlp",
            SchemaKind::Chain => "chain",
            SchemaKind::Hybrid => "hybrid",
        }
    }

    /// The kind in words, with its file format.
    pub fn describe(self) -> &'static str {
        match self {
            SchemaKind::Mlp => "the paper's MLP schema (format bodyschema-schema/1)",
            SchemaKind::Chain => "a kinematic-chain schema (format bodyschema-chain-schema/1)",
            SchemaKind::Hybrid => {
                "a hybrid chain + residual MLP schema (format bodyschema-hybrid-schema/1)"
            }
        }
    }

    /// The `format` string a schema file of this kind carries.
    pub fn format(self) -> &'static str {
        match self {
            SchemaKind::Mlp => FORMAT,
            SchemaKind::Chain => CHAIN_FORMAT,
            SchemaKind::Hybrid => HYBRID_FORMAT,
        }
    }
}

/// What a schema has learnt: a network's weights, or a chain's joints.
#[derive(Debug, Clone, PartialEq)]
pub enum SchemaMap {
    /// The paper's MLP: a feed-forward network with its scaling.
    Mlp(Network),
    /// The kinematic-chain schema: learnt joint axes, points and effector points.
    Chain(ChainSchema),
    /// A chain schema plus an MLP of its residual.
    Hybrid(HybridSchema),
}

/// Typed metadata of the chain schema (`chain_schema`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ChainHeader {
    joint_kinds: Vec<UnitKind>,
    moved_by: Vec<usize>,
}

/// What a schema file says about its network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SchemaMeta {
    /// Name of the robot the schema was learnt for.
    pub robot: String,
    /// Name of the kinematic chain the schema was learnt for.
    pub chain: String,
    /// Joint names in input order.
    pub joints: Vec<String>,
    /// Output names (`<point>_x`, ...).
    pub outputs: Vec<String>,
    /// Unit of the joint inputs (`rad` unless the file says otherwise).
    pub input_unit: String,
    /// Unit of the position outputs (`m` unless the file says otherwise).
    pub output_unit: String,
    /// How the schema was learnt: the data, the command, the learner's record.
    pub training: Training,
}

/// How a schema was learnt (the file's `training` metadata). What readers rely on is typed:
/// the babbling's provenance (its joint ranges and workspace box: where the schema may be
/// trusted), the per-epoch record and the command line. Whatever else a learner records (its
/// parameters, split, timings, figures) is kept in `details` as written.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Training {
    /// The learner (absent in files from before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kind: Option<SchemaKind>,
    /// What the training data was, in words (a file, or the robot and chain babbled).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data: Option<String>,
    /// The training data's provenance: robot, joints, ranges and box it was babbled in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data_meta: Option<crate::babble::DatasetMeta>,
    /// The errors after each epoch of an MLP's training (mm).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub history: Vec<super::train::EpochRecord>,
    /// The command line that learnt it, where one did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
    /// The lever (m) of the hand's three pose markers among the points, when they were babbled
    /// with them: a body taking pose goals through the schema must place its markers there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose_markers_m: Option<f64>,
    /// Everything else the learner recorded, by name.
    #[serde(flatten)]
    pub details: serde_json::Map<String, serde_json::Value>,
}

impl Training {
    /// A record of a `kind` learner's training on data of provenance `data_meta`.
    pub fn new(kind: SchemaKind, data_meta: &crate::babble::DatasetMeta) -> Training {
        Training {
            kind: Some(kind),
            data_meta: Some(data_meta.clone()),
            ..Training::default()
        }
    }

    /// Records `value` under `name` among the details (replacing an earlier one).
    pub fn record(&mut self, name: &str, value: serde_json::Value) {
        self.details.insert(name.into(), value);
    }

    /// The joint ranges the training data was babbled in, where narrower than the limits.
    pub fn joint_ranges(&self) -> Option<&[crate::kinematics::Limits]> {
        self.data_meta.as_ref()?.joint_ranges.as_deref()
    }

    /// The box (m) every training point was kept inside, if the babbling was confined to one.
    pub fn workspace_box_m(&self) -> Option<crate::babble::Aabb> {
        self.data_meta.as_ref()?.workspace_box_m
    }

    /// The test-set error after the last epoch (mm), for an MLP.
    pub fn last_test_rmse_mm(&self) -> Option<f64> {
        self.history.last().map(|e| e.test_rmse_mm)
    }
}

/// A learnt body schema: what it has learnt and what it maps.
#[derive(Debug, Clone, PartialEq)]
pub struct Schema {
    /// The learnt forward model: network weights, chain numbers, or both.
    pub map: SchemaMap,
    /// What the forward model maps: robot, chain, joint and output names, units, training.
    pub meta: SchemaMeta,
}

fn f64_bytes(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

impl Schema {
    /// The paper's MLP schema of a network.
    pub fn mlp_schema(network: Network, meta: SchemaMeta) -> Schema {
        Schema {
            map: SchemaMap::Mlp(network),
            meta,
        }
    }

    /// Which kind of schema this is.
    pub fn kind(&self) -> SchemaKind {
        match self.map {
            SchemaMap::Mlp(_) => SchemaKind::Mlp,
            SchemaMap::Chain(_) => SchemaKind::Chain,
            SchemaMap::Hybrid(_) => SchemaKind::Hybrid,
        }
    }

    /// The network of an MLP schema; a chain schema is refused, naming both kinds.
    pub fn mlp(&self) -> Result<&Network> {
        match &self.map {
            SchemaMap::Mlp(n) => Ok(n),
            _ => Err(self.wrong_kind(SchemaKind::Mlp)),
        }
    }

    /// Mutable network of an MLP schema.
    pub fn mlp_mut(&mut self) -> Result<&mut Network> {
        let kind = self.kind();
        match &mut self.map {
            SchemaMap::Mlp(n) => Ok(n),
            _ => Err(Error::Invalid(format!(
                "schema for robot '{}' is {}; this needs {}",
                self.meta.robot,
                kind.describe(),
                SchemaKind::Mlp.describe()
            ))),
        }
    }

    /// The chain of a kinematic-chain schema; an MLP schema is refused, naming both kinds.
    pub fn chain_schema(&self) -> Result<&ChainSchema> {
        match &self.map {
            SchemaMap::Chain(c) => Ok(c),
            _ => Err(self.wrong_kind(SchemaKind::Chain)),
        }
    }

    fn wrong_kind(&self, needed: SchemaKind) -> Error {
        Error::Invalid(format!(
            "schema for robot '{}' is {}; this needs {}",
            self.meta.robot,
            self.kind().describe(),
            needed.describe()
        ))
    }

    /// Joints taken (inputs), one per joint.
    pub fn n_inputs(&self) -> usize {
        match &self.map {
            SchemaMap::Mlp(n) => n.n_inputs(),
            SchemaMap::Chain(c) => c.dof(),
            SchemaMap::Hybrid(h) => h.chain.dof(),
        }
    }

    /// Coordinates given (outputs): three per point.
    pub fn n_outputs(&self) -> usize {
        match &self.map {
            SchemaMap::Mlp(n) => n.n_outputs(),
            SchemaMap::Chain(c) => c.n_outputs(),
            SchemaMap::Hybrid(h) => h.chain.n_outputs(),
        }
    }

    /// Learnt numbers: weights and biases, or axes and points.
    pub fn n_params(&self) -> usize {
        match &self.map {
            SchemaMap::Mlp(n) => n.n_params(),
            SchemaMap::Chain(c) => c.n_params(),
            SchemaMap::Hybrid(h) => h.chain.n_params() + h.residual.n_params(),
        }
    }

    /// One line saying what the schema is (its layers or joints).
    pub fn summary(&self) -> String {
        match &self.map {
            SchemaMap::Mlp(n) => format!(
                "MLP {} ({} weights)",
                n.sizes()
                    .iter()
                    .map(|s| s.to_string())
                    .collect::<Vec<_>>()
                    .join("-"),
                n.n_params()
            ),
            SchemaMap::Chain(c) => format!(
                "kinematic chain of {} joints, {} points ({} numbers)",
                c.dof(),
                c.effectors.len(),
                c.n_params()
            ),
            SchemaMap::Hybrid(h) => format!(
                "kinematic chain of {} joints ({} numbers) + residual MLP {} ({} weights)",
                h.chain.dof(),
                h.chain.n_params(),
                h.residual
                    .sizes()
                    .iter()
                    .map(|s| s.to_string())
                    .collect::<Vec<_>>()
                    .join("-"),
                h.residual.n_params()
            ),
        }
    }

    /// Points whose three outputs the schema gives, in order.
    pub fn points(&self) -> Vec<String> {
        self.meta
            .outputs
            .chunks(3)
            .map(|c| c[0].trim_end_matches("_x").to_string())
            .collect()
    }

    /// Serialise, with extra named f64 tensors (checkpoint state) and extra metadata.
    pub fn to_bytes(
        &self,
        extra: &[(&str, &[f64])],
        extra_meta: &[(&str, String)],
    ) -> Result<Vec<u8>> {
        let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        let m = &self.meta;
        let mut meta: HashMap<String, String> = HashMap::from([
            ("format".into(), self.kind().format().into()),
            ("robot".into(), m.robot.clone()),
            ("chain".into(), m.chain.clone()),
            ("joints".into(), json(&m.joints)),
            ("outputs".into(), json(&m.outputs)),
            (
                "units".into(),
                serde_json::json!({"input": m.input_unit, "output": m.output_unit}).to_string(),
            ),
            ("training".into(), json(&m.training)),
            ("crate_version".into(), env!("CARGO_PKG_VERSION").into()),
        ]);
        match &self.map {
            SchemaMap::Mlp(net) => mlp_tensors(net, "", &mut tensors, &mut meta),
            SchemaMap::Chain(c) => chain_tensors(c, &mut tensors, &mut meta),
            SchemaMap::Hybrid(h) => {
                chain_tensors(&h.chain, &mut tensors, &mut meta);
                mlp_tensors(&h.residual, "residual.", &mut tensors, &mut meta);
            }
        }
        for (name, v) in extra {
            tensors.push((name.to_string(), vec![v.len()], f64_bytes(v)));
        }
        let views = tensors
            .iter()
            .map(|(n, shape, bytes)| {
                TensorView::new(Dtype::F64, shape.clone(), bytes)
                    .map(|v| (n.clone(), v))
                    .map_err(|e| Error::Invalid(format!("tensor {n}: {e}")))
            })
            .collect::<Result<Vec<_>>>()?;
        for (k, v) in extra_meta {
            meta.insert(k.to_string(), v.clone());
        }
        safetensors::serialize(views, Some(meta))
            .map_err(|e| Error::Invalid(format!("serialising the schema: {e}")))
    }

    /// Write the schema file (safetensors) to `path`, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::io::write_atomic(path, &self.to_bytes(&[], &[])?)
    }

    /// Parse a schema from bytes; `name` labels errors.
    pub fn from_bytes(bytes: &[u8], name: &str) -> Result<Schema> {
        Ok(SchemaFile::parse(bytes, name)?.schema)
    }

    /// Read a schema file of any kind, checking its tensors against its metadata; extra tensors
    /// and metadata are dropped.
    pub fn load(path: &Path) -> Result<Schema> {
        let bytes = read_schema_file(path)?;
        Ok(SchemaFile::parse(&bytes, &path.display().to_string())?.schema)
    }

    /// The posterior of a chain schema's numbers, where its fit recorded one (a hybrid
    /// schema's is its chain's, without its residual network); `None` for an MLP or a file
    /// without it.
    pub fn posterior(&self) -> Result<Option<crate::schema::uncertainty::Posterior>> {
        use crate::schema::uncertainty::{POSTERIOR_KEY, Posterior, PosteriorRecord};
        let Some(v) = self.meta.training.details.get(POSTERIOR_KEY) else {
            return Ok(None);
        };
        let chain = match &self.map {
            SchemaMap::Chain(c) => c,
            SchemaMap::Hybrid(h) => &h.chain,
            SchemaMap::Mlp(_) => return Ok(None),
        };
        let r: PosteriorRecord = serde_json::from_value(v.clone())
            .map_err(|e| Error::Invalid(format!("schema's training record: posterior: {e}")))?;
        Posterior::from_record(chain, &r, "schema's training record").map(Some)
    }

    /// Check that the schema was learnt for this chain (robot, joints in order, outputs).
    pub fn check_chain(&self, chain: &Chain) -> Result<()> {
        let robot = &chain.model().name;
        if &self.meta.robot != robot {
            return Err(Error::Invalid(format!(
                "schema was learnt for robot '{}', not '{robot}'",
                self.meta.robot
            )));
        }
        let joints: Vec<&str> = chain.joint_names().collect();
        if self.meta.joints != joints {
            return Err(Error::Invalid(format!(
                "schema takes joints [{}] but chain '{}' has [{}]",
                self.meta.joints.join(", "),
                chain.name(),
                joints.join(", ")
            )));
        }
        let points: Vec<String> = chain.point_names().map(String::from).collect();
        if self.points() != points {
            return Err(Error::Invalid(format!(
                "schema gives points [{}] but the chain has [{}]",
                self.points().join(", "),
                points.join(", ")
            )));
        }
        Ok(())
    }
}

/// The largest safetensors header read (bytes): the format's own bound, which its parser refuses
/// past anyway.
pub const HEADER_LIMIT: u64 = 100_000_000;

/// A parsed schema file: the schema plus any extra tensors and metadata (checkpoints).
pub struct SchemaFile {
    /// The schema the file holds.
    pub schema: Schema,
    /// Tensors not part of the schema (a checkpoint's state), by name, flattened.
    pub extra: HashMap<String, Vec<f64>>,
    /// The file's whole `__metadata__` map, the schema's own entries included.
    pub metadata: HashMap<String, String>,
}
