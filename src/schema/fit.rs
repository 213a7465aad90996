//! From a data set to a schema: the network for the data's shape, its metadata, one training run.

use super::file::{Schema, SchemaMeta};
use super::network::{Activation, Network};
use super::train::{Observer, Prepared, SplitSizes, TrainParams, TrainState, train};
use crate::babble::Dataset;
use crate::error::{Error, Result};

/// The activation of each of `n_hidden` hidden layers from one for all, or one per layer;
/// a linear hidden layer is refused.
pub fn hidden_activations(n_hidden: usize, activations: &[Activation]) -> Result<Vec<Activation>> {
    let per_layer = match activations.len() {
        1 => vec![activations[0]; n_hidden],
        n if n == n_hidden => activations.to_vec(),
        n => {
            return Err(Error::Invalid(format!(
                "{n} hidden activations for {n_hidden} hidden layers (give one, or one per layer)"
            )));
        }
    };
    if per_layer.contains(&Activation::Linear) {
        return Err(Error::Invalid(
            "a linear hidden layer adds nothing a linear output does not; use tanh, logistic or sin"
                .into(),
        ));
    }
    Ok(per_layer)
}

/// A network `joints → hidden... → outputs` with a linear output; `activations` as in
/// [`hidden_activations`].
pub fn network_for(
    data: &Dataset,
    hidden: &[usize],
    activations: &[Activation],
    seed: u64,
) -> Result<Network> {
    let mut acts = hidden_activations(hidden.len(), activations)?;
    let mut sizes = vec![data.n_joints()];
    sizes.extend(hidden);
    sizes.push(data.n_outputs());
    acts.push(Activation::Linear);
    Network::new(&sizes, &acts, seed)
}

/// Schema metadata for a network learnt on `data` (training description left empty).
pub fn meta_for(data: &Dataset) -> SchemaMeta {
    SchemaMeta {
        robot: data.meta.robot.clone(),
        chain: data.meta.chain.clone(),
        joints: data.meta.joints.clone(),
        outputs: data
            .meta
            .points
            .iter()
            .flat_map(|p| ["x", "y", "z"].map(|c| format!("{p}_{c}")))
            .collect(),
        input_unit: "rad".into(),
        output_unit: "m".into(),
        training: serde_json::Value::Null,
    }
}

/// One training run from scratch: split (seeded by `params.seed`), train, return the schema with
/// its best weights, the final state and the prepared sets.
pub fn fit(
    data: &Dataset,
    split: SplitSizes,
    hidden: &[usize],
    activations: &[Activation],
    params: &TrainParams,
    observer: &mut dyn Observer,
) -> Result<(Schema, TrainState, Prepared)> {
    let prepared = Prepared::split(data, split, params.seed)?;
    let mut net = network_for(data, hidden, activations, params.seed)?;
    let mut state = TrainState::new(&net, params);
    train(&mut net, &prepared, params, &mut state, observer)?;
    let mut meta = meta_for(data);
    meta.training = serde_json::json!({
        "data_meta": data.meta,
        "split": split,
        "params": params,
        "epochs": state.history.len(),
        "stop_reason": state.stop_reason,
        "train_seconds": state.elapsed_s,
        "history": state.history,
    });
    Ok((Schema { network: net, meta }, state, prepared))
}
