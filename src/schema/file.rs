//! The schema file: network weights in safetensors, with metadata saying what they mean.
//!
//! Tensors (f64, little-endian): `layer{i}.weight` (`units × inputs`), `layer{i}.bias`,
//! `input.offset`, `input.scale`, `output.offset`, `output.scale`. Metadata (`__metadata__`,
//! strings): `format`, `robot`, `chain`, `joints` (JSON list, input order), `outputs` (JSON list),
//! `units` (JSON), `activations` (JSON list), `layers` (JSON list of sizes), `training` (JSON),
//! `crate_version`. Extra tensors (a training checkpoint's state) may follow under other names.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{DMatrix, DVector};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use serde::{Deserialize, Serialize};

use super::network::{Activation, Layer, Network, Scaling};
use crate::error::{Error, Result};
use crate::kinematics::Chain;

pub const FORMAT: &str = "bodyschema-schema/1";

/// What a schema file says about its network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SchemaMeta {
    pub robot: String,
    pub chain: String,
    /// Joint names in input order.
    pub joints: Vec<String>,
    /// Output names (`<point>_x`, ...).
    pub outputs: Vec<String>,
    pub input_unit: String,
    pub output_unit: String,
    /// Free-form description of the training (data, command line, figures), as JSON.
    pub training: serde_json::Value,
}

/// A learnt body schema: the network and what it maps.
#[derive(Debug, Clone, PartialEq)]
pub struct Schema {
    pub network: Network,
    pub meta: SchemaMeta,
}

fn f64_bytes(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

impl Schema {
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
        let net = &self.network;
        let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        for (i, l) in net.layers.iter().enumerate() {
            let (r, c) = l.weights.shape();
            let row_major: Vec<f64> = (0..r)
                .flat_map(|i| l.weights.row(i).iter().copied().collect::<Vec<_>>())
                .collect();
            tensors.push((
                format!("layer{i}.weight"),
                vec![r, c],
                f64_bytes(&row_major),
            ));
            tensors.push((
                format!("layer{i}.bias"),
                vec![r],
                f64_bytes(l.bias.as_slice()),
            ));
        }
        for (name, s) in [("input", &net.input), ("output", &net.output)] {
            tensors.push((
                format!("{name}.offset"),
                vec![s.offset.len()],
                f64_bytes(&s.offset),
            ));
            tensors.push((
                format!("{name}.scale"),
                vec![s.scale.len()],
                f64_bytes(&s.scale),
            ));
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
        let m = &self.meta;
        let mut meta: HashMap<String, String> = HashMap::from([
            ("format".into(), FORMAT.into()),
            ("robot".into(), m.robot.clone()),
            ("chain".into(), m.chain.clone()),
            ("joints".into(), json(&m.joints)),
            ("outputs".into(), json(&m.outputs)),
            (
                "units".into(),
                serde_json::json!({"input": m.input_unit, "output": m.output_unit}).to_string(),
            ),
            (
                "activations".into(),
                json(
                    &net.layers
                        .iter()
                        .map(|l| l.activation.name())
                        .collect::<Vec<_>>(),
                ),
            ),
            ("layers".into(), json(&net.sizes())),
            ("training".into(), m.training.to_string()),
            ("crate_version".into(), env!("CARGO_PKG_VERSION").into()),
        ]);
        for (k, v) in extra_meta {
            meta.insert(k.to_string(), v.clone());
        }
        safetensors::serialize(views, Some(meta))
            .map_err(|e| Error::Invalid(format!("serialising the schema: {e}")))
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        crate::io::write_atomic(path, &self.to_bytes(&[], &[])?)
    }

    /// Parse a schema from bytes; `name` labels errors.
    pub fn from_bytes(bytes: &[u8], name: &str) -> Result<Schema> {
        Ok(SchemaFile::parse(bytes, name)?.schema)
    }

    pub fn load(path: &Path) -> Result<Schema> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Ok(SchemaFile::parse(&bytes, &path.display().to_string())?.schema)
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

/// A parsed schema file: the schema plus any extra tensors and metadata (checkpoints).
pub struct SchemaFile {
    pub schema: Schema,
    pub extra: HashMap<String, Vec<f64>>,
    pub metadata: HashMap<String, String>,
}

impl SchemaFile {
    pub fn read(path: &Path) -> Result<SchemaFile> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        SchemaFile::parse(&bytes, &path.display().to_string())
    }

    pub fn parse(bytes: &[u8], file: &str) -> Result<SchemaFile> {
        let err = |m: String| Error::Invalid(format!("schema {file}: {m}"));
        let st = SafeTensors::deserialize(bytes).map_err(|e| {
            err(format!(
                "not a valid safetensors file (truncated or corrupt?): {e}"
            ))
        })?;
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|e| err(format!("unreadable header: {e}")))?;
        let meta = header
            .metadata()
            .clone()
            .ok_or_else(|| err("no metadata".into()))?;
        let get = |k: &str| {
            meta.get(k)
                .cloned()
                .ok_or_else(|| err(format!("metadata has no '{k}'")))
        };
        let format = get("format")?;
        if format != FORMAT {
            return Err(err(format!("format '{format}' is not '{FORMAT}'")));
        }
        let parse_json = |k: &str| -> Result<serde_json::Value> {
            serde_json::from_str(&get(k)?).map_err(|e| err(format!("metadata '{k}': {e}")))
        };
        let strings = |k: &str| -> Result<Vec<String>> {
            serde_json::from_value(parse_json(k)?).map_err(|e| err(format!("metadata '{k}': {e}")))
        };
        let sizes: Vec<usize> = serde_json::from_value(parse_json("layers")?)
            .map_err(|e| err(format!("metadata 'layers': {e}")))?;
        let acts = strings("activations")?
            .iter()
            .map(|a| Activation::parse(a))
            .collect::<Result<Vec<_>>>()
            .map_err(|e| err(e.to_string()))?;
        if sizes.len() < 2 || acts.len() != sizes.len() - 1 {
            return Err(err(format!(
                "metadata: {} layer sizes and {} activations do not match",
                sizes.len(),
                acts.len()
            )));
        }
        let tensor = |name: &str, shape: &[usize]| -> Result<Vec<f64>> {
            let t = st
                .tensor(name)
                .map_err(|_| err(format!("tensor '{name}' is missing")))?;
            if t.dtype() != Dtype::F64 {
                return Err(err(format!(
                    "tensor '{name}' is {:?}, expected F64",
                    t.dtype()
                )));
            }
            if t.shape() != shape {
                return Err(err(format!(
                    "tensor '{name}' has shape {:?}, the metadata says {shape:?}",
                    t.shape()
                )));
            }
            Ok(t.data()
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
                .collect())
        };
        let mut layers = Vec::new();
        for (i, (w, &activation)) in sizes.windows(2).zip(&acts).enumerate() {
            let (nin, nout) = (w[0], w[1]);
            let wv = tensor(&format!("layer{i}.weight"), &[nout, nin])?;
            let bv = tensor(&format!("layer{i}.bias"), &[nout])?;
            layers.push(Layer {
                weights: DMatrix::from_row_slice(nout, nin, &wv),
                bias: DVector::from_vec(bv),
                activation,
            });
        }
        let (nin, nout) = (sizes[0], *sizes.last().expect("sizes"));
        let network = Network {
            layers,
            input: Scaling {
                offset: tensor("input.offset", &[nin])?,
                scale: tensor("input.scale", &[nin])?,
            },
            output: Scaling {
                offset: tensor("output.offset", &[nout])?,
                scale: tensor("output.scale", &[nout])?,
            },
        };
        network.validate().map_err(|e| err(e.to_string()))?;
        let units = parse_json("units")?;
        let joints = strings("joints")?;
        let outputs = strings("outputs")?;
        if joints.len() != nin || outputs.len() != nout || nout % 3 != 0 {
            return Err(err(format!(
                "metadata lists {} joints and {} outputs for a {nin} -> {nout} network (outputs come in x, y, z triples)",
                joints.len(),
                outputs.len()
            )));
        }
        let schema = Schema {
            network,
            meta: SchemaMeta {
                robot: get("robot")?,
                chain: get("chain")?,
                joints,
                outputs,
                input_unit: units["input"].as_str().unwrap_or("rad").to_string(),
                output_unit: units["output"].as_str().unwrap_or("m").to_string(),
                training: parse_json("training")?,
            },
        };
        let known: Vec<String> = (0..sizes.len() - 1)
            .flat_map(|i| [format!("layer{i}.weight"), format!("layer{i}.bias")])
            .chain(
                [
                    "input.offset",
                    "input.scale",
                    "output.offset",
                    "output.scale",
                ]
                .iter()
                .map(|s| s.to_string()),
            )
            .collect();
        let mut extra = HashMap::new();
        for name in st.names() {
            if !known.iter().any(|k| k == name) {
                let t = st.tensor(name).map_err(|e| err(e.to_string()))?;
                let n = t.shape().iter().product();
                extra.insert(name.to_string(), tensor(name, &[n])?);
            }
        }
        Ok(SchemaFile {
            schema,
            extra,
            metadata: meta,
        })
    }
}

fn json<T: Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).expect("serialisable")
}
