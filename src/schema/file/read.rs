//! Reading a schema file: the file checked before its bulk is read, the safetensors header and
//! metadata, and each kind's tensors.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{DMatrix, DVector, Vector3};
use safetensors::{Dtype, SafeTensors};

use super::*;

/// The bytes of schema file `path`, checked before the bulk is read: a regular file (a device or
/// FIFO is refused unopened, not read until a limit), at most [`crate::io::SCHEMA_LIMIT`] bytes,
/// whose header claims no more than [`HEADER_LIMIT`] bytes and no more than the file holds.
pub(super) fn read_schema_file(path: &Path) -> Result<Vec<u8>> {
    use std::io::Read;
    let what = "schema file";
    let (f, meta) = crate::io::open_regular(path, what)?;
    let len = meta.len();
    let limit = crate::io::SCHEMA_LIMIT;
    if len > limit {
        return Err(crate::io::too_large(path, limit, what));
    }
    let mut bytes = Vec::new();
    let mut f = f.take(limit + 1);
    (&mut f)
        .take(8)
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    if let Ok(head) = <[u8; 8]>::try_from(bytes.as_slice()) {
        let n = u64::from_le_bytes(head);
        if n > HEADER_LIMIT || n > len.saturating_sub(8) {
            return Err(Error::Invalid(format!(
                "schema {}: not a valid safetensors file ({}): its header claims {n} bytes, {}",
                path.display(),
                if n > HEADER_LIMIT {
                    "corrupt?"
                } else {
                    "truncated or corrupt?"
                },
                if n > HEADER_LIMIT {
                    format!("over the format's most ({HEADER_LIMIT})")
                } else {
                    format!("but the file holds {len} in all")
                }
            )));
        }
    }
    bytes
        .try_reserve_exact(len.saturating_sub(8) as usize)
        .map_err(|_| {
            Error::Invalid(format!(
                "{}: cannot hold {} MiB of it in memory (a {what})",
                path.display(),
                len >> 20
            ))
        })?;
    f.read_to_end(&mut bytes).map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > limit {
        return Err(crate::io::too_large(path, limit, what));
    }
    Ok(bytes)
}

impl SchemaFile {
    /// Read a schema file with its extra tensors and metadata.
    pub fn read(path: &Path) -> Result<SchemaFile> {
        let bytes = read_schema_file(path)?;
        SchemaFile::parse(&bytes, &path.display().to_string())
    }

    /// Parse the bytes of a schema file; `file` names it in errors.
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
        let parse_json = |k: &str| -> Result<serde_json::Value> {
            serde_json::from_str(&get(k)?).map_err(|e| err(format!("metadata '{k}': {e}")))
        };
        let strings = |k: &str| -> Result<Vec<String>> {
            serde_json::from_value(parse_json(k)?).map_err(|e| err(format!("metadata '{k}': {e}")))
        };
        let optional_strings = |k: &str| -> Result<Option<Vec<String>>> {
            meta.contains_key(k).then(|| strings(k)).transpose()
        };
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
        let kind = kind_of(&get("format")?, &err)?;
        let joints = strings("joints")?;
        let outputs = strings("outputs")?;
        let (map, known) = read_map(
            kind,
            joints.len(),
            &parse_json,
            &optional_strings,
            &tensor,
            &err,
        )?;
        let (nin, nout) = match &map {
            SchemaMap::Mlp(n) => (n.n_inputs(), n.n_outputs()),
            SchemaMap::Chain(c) => (c.dof(), c.n_outputs()),
            SchemaMap::Hybrid(h) => (h.chain.dof(), h.chain.n_outputs()),
        };
        if joints.len() != nin || outputs.len() != nout || nout % 3 != 0 {
            return Err(err(format!(
                "metadata lists {} joints and {} outputs for a {nin} -> {nout} schema (outputs come in x, y, z triples)",
                joints.len(),
                outputs.len()
            )));
        }
        let units = parse_json("units")?;
        let schema = Schema {
            map,
            meta: SchemaMeta {
                robot: get("robot")?,
                chain: get("chain")?,
                joints,
                outputs,
                input_unit: unit(&units, "input", "rad", &err)?,
                output_unit: unit(&units, "output", "m", &err)?,
                training: match parse_json("training")? {
                    serde_json::Value::Null => Training::default(),
                    v => serde_json::from_value(v)
                        .map_err(|e| err(format!("metadata 'training': {e}")))?,
                },
            },
        };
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

/// The kind of schema a file's `format` names.
fn kind_of(format: &str, err: &dyn Fn(String) -> Error) -> Result<SchemaKind> {
    match format {
        FORMAT => Ok(SchemaKind::Mlp),
        CHAIN_FORMAT => Ok(SchemaKind::Chain),
        HYBRID_FORMAT => Ok(SchemaKind::Hybrid),
        _ => Err(err(format!(
            "format '{format}' is none of '{FORMAT}' (MLP), '{CHAIN_FORMAT}' (kinematic chain), '{HYBRID_FORMAT}' (hybrid)"
        ))),
    }
}

/// The map of a schema file of `kind`, and the names of its tensors.
fn read_map(
    kind: SchemaKind,
    n_joints: usize,
    parse_json: &JsonReader,
    optional_strings: &dyn Fn(&str) -> Result<Option<Vec<String>>>,
    tensor: &TensorReader,
    err: &dyn Fn(String) -> Error,
) -> Result<(SchemaMap, Vec<String>)> {
    Ok(match kind {
        SchemaKind::Mlp => {
            let (net, known) = parse_mlp("", parse_json, optional_strings, tensor, err)?;
            (SchemaMap::Mlp(net), known)
        }
        SchemaKind::Chain => {
            let (c, known) = parse_chain(parse_json, tensor, err, n_joints)?;
            (SchemaMap::Chain(c), known)
        }
        SchemaKind::Hybrid => {
            let (chain, mut known) = parse_chain(parse_json, tensor, err, n_joints)?;
            let (residual, more) =
                parse_mlp("residual.", parse_json, optional_strings, tensor, err)?;
            if residual.n_inputs() != chain.dof() || residual.n_outputs() != chain.n_outputs() {
                return Err(err(format!(
                    "the residual network maps {} -> {}, the chain {} joints -> {} coordinates",
                    residual.n_inputs(),
                    residual.n_outputs(),
                    chain.dof(),
                    chain.n_outputs()
                )));
            }
            known.extend(more);
            (SchemaMap::Hybrid(HybridSchema { chain, residual }), known)
        }
    })
}

/// A unit of the metadata's `units` (`default` where it gives none).
fn unit(
    units: &serde_json::Value,
    k: &str,
    default: &str,
    err: &dyn Fn(String) -> Error,
) -> Result<String> {
    match &units[k] {
        serde_json::Value::Null => Ok(default.to_string()),
        serde_json::Value::String(s) => Ok(s.clone()),
        other => Err(err(format!(
            "metadata 'units'.{k} is {other}, not a string"
        ))),
    }
}

type TensorReader<'a> = dyn Fn(&str, &[usize]) -> Result<Vec<f64>> + 'a;
type JsonReader<'a> = dyn Fn(&str) -> Result<serde_json::Value> + 'a;

/// The network of an MLP schema file (tensor and metadata names after `prefix`), and the names
/// of its tensors.
fn parse_mlp(
    prefix: &str,
    parse_json: &JsonReader,
    strings: &dyn Fn(&str) -> Result<Option<Vec<String>>>,
    tensor: &TensorReader,
    err: &dyn Fn(String) -> Error,
) -> Result<(Network, Vec<String>)> {
    let sizes: Vec<usize> = serde_json::from_value(parse_json(&format!("{prefix}layers"))?)
        .map_err(|e| err(format!("metadata '{prefix}layers': {e}")))?;
    let acts = strings(&format!("{prefix}activations"))?
        .ok_or_else(|| err(format!("metadata has no '{prefix}activations'")))?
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
    let mut layers = Vec::new();
    for (i, (w, &activation)) in sizes.windows(2).zip(&acts).enumerate() {
        let (nin, nout) = (w[0], w[1]);
        let wv = tensor(&format!("{prefix}layer{i}.weight"), &[nout, nin])?;
        let bv = tensor(&format!("{prefix}layer{i}.bias"), &[nout])?;
        layers.push(Layer {
            weights: DMatrix::from_row_slice(nout, nin, &wv),
            bias: DVector::from_vec(bv),
            activation,
        });
    }
    // Files before the encoding existed take every joint linearly.
    let encoding = match strings(&format!("{prefix}input_encoding"))? {
        Some(names) => names
            .iter()
            .map(|n| JointEncoding::parse(n))
            .collect::<Result<Vec<_>>>()
            .map_err(|e| err(format!("metadata '{prefix}input_encoding': {e}")))?,
        None => vec![JointEncoding::Linear; sizes[0]],
    };
    if encoded_width(&encoding) != sizes[0] {
        return Err(err(format!(
            "metadata '{prefix}input_encoding': {} joints taking {} network inputs, but '{prefix}layers' starts with {}",
            encoding.len(),
            encoded_width(&encoding),
            sizes[0]
        )));
    }
    let (nin, nout) = (encoding.len(), *sizes.last().expect("sizes"));
    let network = Network {
        layers,
        encoding,
        input: Scaling {
            offset: tensor(&format!("{prefix}input.offset"), &[nin])?,
            scale: tensor(&format!("{prefix}input.scale"), &[nin])?,
        },
        output: Scaling {
            offset: tensor(&format!("{prefix}output.offset"), &[nout])?,
            scale: tensor(&format!("{prefix}output.scale"), &[nout])?,
        },
    };
    network.validate().map_err(|e| err(e.to_string()))?;
    let known = (0..sizes.len() - 1)
        .flat_map(|i| {
            [
                format!("{prefix}layer{i}.weight"),
                format!("{prefix}layer{i}.bias"),
            ]
        })
        .chain(
            [
                "input.offset",
                "input.scale",
                "output.offset",
                "output.scale",
            ]
            .iter()
            .map(|s| format!("{prefix}{s}")),
        )
        .collect();
    Ok((network, known))
}

/// The chain of a kinematic-chain schema file, and the names of its tensors.
fn parse_chain(
    parse_json: &JsonReader,
    tensor: &TensorReader,
    err: &dyn Fn(String) -> Error,
    n_joints: usize,
) -> Result<(ChainSchema, Vec<String>)> {
    let header: ChainHeader = serde_json::from_value(parse_json("chain_schema")?)
        .map_err(|e| err(format!("metadata 'chain_schema': {e}")))?;
    let n = header.joint_kinds.len();
    if n != n_joints {
        return Err(err(format!(
            "metadata 'chain_schema' has {n} joint kinds, 'joints' lists {n_joints}"
        )));
    }
    let p = header.moved_by.len();
    let axes = tensor("joint.axis", &[n, 3])?;
    let points = tensor("joint.point", &[n, 3])?;
    let eff = tensor("effector.point", &[p, 3])?;
    let v3 = |v: &[f64], i: usize| Vector3::new(v[3 * i], v[3 * i + 1], v[3 * i + 2]);
    let chain = ChainSchema {
        joints: header
            .joint_kinds
            .iter()
            .enumerate()
            .map(|(i, &kind)| JointUnit {
                kind,
                axis: v3(&axes, i),
                point: v3(&points, i),
            })
            .collect(),
        effectors: header
            .moved_by
            .iter()
            .enumerate()
            .map(|(i, &moved_by)| EffectorUnit {
                point: v3(&eff, i),
                moved_by,
            })
            .collect(),
    };
    chain.validate().map_err(|e| err(e.to_string()))?;
    let known = ["joint.axis", "joint.point", "effector.point"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    Ok((chain, known))
}
