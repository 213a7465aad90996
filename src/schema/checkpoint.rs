//! Training checkpoints: the schema file format plus the trainer's state, written atomically after
//! every epoch, so an interrupted run (even kill -9) resumes to the same weights.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::file::{Schema, SchemaFile};
use super::train::{TrainParams, TrainState};
use crate::error::{Error, Result};

/// What a checkpoint must agree on with the run that resumes it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RunIdentity {
    /// The training settings.
    pub params: TrainParams,
    /// The network's layer sizes `[network inputs, hidden..., outputs]`.
    pub layers: Vec<usize>,
    /// The name of each layer's activation.
    pub activations: Vec<String>,
    /// Sizes of the training, validation and test sets.
    pub split: super::train::SplitSizes,
    /// Seed of the random split.
    pub split_seed: u64,
    /// FNV-1a hash of the data set's numbers.
    pub data_hash: String,
    /// FNV-1a hash of the starting weights when the run continues a schema (`train --init`).
    #[serde(default)]
    pub init: Option<String>,
}

/// FNV-1a over the bit patterns of the values: identifies a data set.
pub fn data_hash(values: impl IntoIterator<Item = f64>) -> String {
    let mut h: u64 = 0xcbf29ce484222325;
    for v in values {
        for b in v.to_bits().to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x100000001b3);
        }
    }
    format!("{h:016x}")
}

#[derive(Serialize, Deserialize)]
struct Scalars {
    best_val: f64,
    fails: usize,
    mu: f64,
    adam_epochs_done: usize,
    lm_epochs_done: usize,
    adam_t: u64,
    elapsed_s: f64,
    history: Vec<super::train::EpochRecord>,
    finished: bool,
    stop_reason: String,
}

/// Write a checkpoint atomically: `schema` with the state's current weights, the rest of the
/// trainer's state (best weights, Adam moments, μ, history) and the run's identity.
pub fn save(path: &Path, schema: &Schema, state: &TrainState, id: &RunIdentity) -> Result<()> {
    let scalars = Scalars {
        best_val: state.best_val,
        fails: state.fails,
        mu: state.mu,
        adam_epochs_done: state.adam_epochs_done,
        lm_epochs_done: state.lm_epochs_done,
        adam_t: state.adam_t,
        elapsed_s: state.elapsed_s,
        history: state.history.clone(),
        finished: state.finished,
        stop_reason: state.stop_reason.clone(),
    };
    let mut schema = schema.clone();
    schema.mlp_mut()?.set_params(&state.params);
    let bytes = schema.to_bytes(
        &[
            ("state.best_params", &state.best_params),
            ("state.adam_m", &state.adam_m),
            ("state.adam_v", &state.adam_v),
        ],
        &[
            (
                "train_state",
                serde_json::to_string(&scalars).expect("serialisable"),
            ),
            (
                "run_identity",
                serde_json::to_string(id).expect("serialisable"),
            ),
        ],
    )?;
    crate::io::write_atomic(path, &bytes)
}

/// Load a checkpoint; it must belong to a run with identity `id`.
pub fn load(path: &Path, id: &RunIdentity) -> Result<(Schema, TrainState)> {
    let f = SchemaFile::read(path)?;
    let file = path.display();
    let err = |m: String| Error::Invalid(format!("checkpoint {file}: {m}"));
    let get = |k: &str| {
        f.metadata
            .get(k)
            .ok_or_else(|| err(format!("no '{k}' (not a training checkpoint?)")))
    };
    let saved: RunIdentity =
        serde_json::from_str(get("run_identity")?).map_err(|e| err(e.to_string()))?;
    if &saved != id {
        let a = serde_json::to_value(&saved).expect("json");
        let b = serde_json::to_value(id).expect("json");
        let differ: Vec<String> = diff_fields(&a, &b, "");
        return Err(err(format!(
            "it was made by a run with other settings ({}); start afresh without --resume or use the same settings",
            differ.join(", ")
        )));
    }
    let s: Scalars = serde_json::from_str(get("train_state")?).map_err(|e| err(e.to_string()))?;
    let vec = |k: &str| {
        f.extra
            .get(k)
            .cloned()
            .ok_or_else(|| err(format!("tensor '{k}' is missing")))
    };
    let state = TrainState {
        params: f.schema.mlp()?.params(),
        best_params: vec("state.best_params")?,
        adam_m: vec("state.adam_m")?,
        adam_v: vec("state.adam_v")?,
        best_val: s.best_val,
        fails: s.fails,
        mu: s.mu,
        adam_epochs_done: s.adam_epochs_done,
        lm_epochs_done: s.lm_epochs_done,
        adam_t: s.adam_t,
        elapsed_s: s.elapsed_s,
        history: s.history,
        finished: s.finished,
        stop_reason: s.stop_reason,
    };
    let p = state.params.len();
    if [&state.best_params, &state.adam_m, &state.adam_v]
        .iter()
        .any(|v| v.len() != p)
    {
        return Err(err(
            "state tensors do not match the network's parameter count".into(),
        ));
    }
    Ok((f.schema, state))
}

fn diff_fields(a: &serde_json::Value, b: &serde_json::Value, at: &str) -> Vec<String> {
    match (a, b) {
        (serde_json::Value::Object(x), serde_json::Value::Object(y)) => x
            .iter()
            .flat_map(|(k, v)| {
                let path = if at.is_empty() {
                    k.clone()
                } else {
                    format!("{at}.{k}")
                };
                match y.get(k) {
                    Some(w) => diff_fields(v, w, &path),
                    None => vec![path],
                }
            })
            .collect(),
        _ if a != b => vec![format!("{at}: {a} vs {b}")],
        _ => vec![],
    }
}
