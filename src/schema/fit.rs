//! From a data set to a schema: the network for the data's shape, its metadata, one training run;
//! or the kinematic-chain schema of the data's joints, fitted from several starts.

use super::chain::{ChainSchema, UnitKind};
use super::chain_fit::{
    ChainFit, ChainFitParams, ChainShape, Observations, StartReport, fit_chain, fit_chain_map,
};
use super::file::{Schema, SchemaKind, SchemaMap, SchemaMeta, Training};
use super::mlp::{Activation, JointEncoding, Network, encoded_width};
use super::prior::{DescriptionPrior, Tolerance};
use super::train::{Method, Observer, Prepared, SplitSizes, TrainParams, TrainState, train};
use crate::babble::Dataset;
use crate::error::{Error, Result};
use crate::kinematics::Chain;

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

/// A network `joints → hidden... → outputs` with a linear output, every joint entering
/// linearly (the paper's); `activations` as in [`hidden_activations`].
pub fn network_for(
    data: &Dataset,
    hidden: &[usize],
    activations: &[Activation],
    seed: u64,
) -> Result<Network> {
    let linear = vec![JointEncoding::Linear; data.n_joints()];
    encoded_network_for(data, hidden, activations, &linear, seed)
}

/// [`network_for`] with the joints entering as `encoding` says.
pub fn encoded_network_for(
    data: &Dataset,
    hidden: &[usize],
    activations: &[Activation],
    encoding: &[JointEncoding],
    seed: u64,
) -> Result<Network> {
    if encoding.len() != data.n_joints() {
        return Err(Error::Invalid(format!(
            "an input encoding of {} joints for a data set of {}",
            encoding.len(),
            data.n_joints()
        )));
    }
    let mut acts = hidden_activations(hidden.len(), activations)?;
    let mut sizes = vec![encoded_width(encoding)];
    sizes.extend(hidden);
    sizes.push(data.n_outputs());
    acts.push(Activation::Linear);
    Network::with_encoding(&sizes, &acts, encoding, seed)
}

/// Periodic for each revolute joint (unit rad) whose values in `data` span a full turn (to
/// within 1 %, for a finite sample of it), linear otherwise.
pub fn wrapping_encoding(data: &Dataset) -> Vec<JointEncoding> {
    (0..data.n_joints())
        .map(|k| {
            let (lo, hi) = (0..data.len())
                .map(|i| data.joints_of(i)[k])
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(v), b.max(v))
                });
            let revolute = data.meta.joint_units.get(k).is_none_or(|u| u == "rad");
            JointEncoding::for_range(revolute, lo, hi + 0.01 * std::f64::consts::TAU)
        })
        .collect()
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
        training: Training::default(),
    }
}

/// How an MLP schema is learnt: its shape, how the joints enter, and the training schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct MlpRecipe {
    /// Widths of the hidden layers.
    pub hidden: Vec<usize>,
    /// One for all hidden layers, or one per layer.
    pub activations: Vec<Activation>,
    /// How each joint enters the network, one per joint.
    pub encoding: Vec<JointEncoding>,
    /// The training schedule and its settings.
    pub params: TrainParams,
    /// Samples to babble when there is no data set.
    pub samples: usize,
}

impl MlpRecipe {
    /// Chosen from the data's shape with no tuning: every joint that turns a full circle
    /// enters as (sin, cos); four sin hidden layers, 40 wide, wider for more inputs or
    /// points; 30 Adam epochs then Levenberg–Marquardt with JᵀJ on a fresh 10,000-sample subset
    /// each epoch and gain-ratio damping; at most 15 min.
    pub fn automatic(data: &Dataset) -> MlpRecipe {
        let encoding = wrapping_encoding(data);
        let width = (40usize)
            .max(3 * encoded_width(&encoding))
            .max(4 * data.n_outputs())
            .next_multiple_of(4);
        MlpRecipe {
            hidden: vec![width; 4],
            activations: vec![Activation::Sin],
            encoding,
            params: Recipe::Auto.params(),
            samples: Recipe::Auto.samples(),
        }
    }

    /// The paper's: a 48-55 tanh network, joints scaled linearly, Levenberg–Marquardt over all
    /// training samples, 100 epochs at most.
    pub fn paper(data: &Dataset) -> MlpRecipe {
        MlpRecipe {
            hidden: vec![48, 55],
            activations: vec![Activation::Tanh],
            encoding: vec![JointEncoding::Linear; data.n_joints()],
            params: Recipe::Paper.params(),
            samples: Recipe::Paper.samples(),
        }
    }
}

/// Which [`MlpRecipe`] the settings not given come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Recipe {
    /// [`MlpRecipe::automatic`].
    #[default]
    Auto,
    /// [`MlpRecipe::paper`].
    Paper,
}

impl Recipe {
    /// The recipe for `data`.
    pub fn for_data(self, data: &Dataset) -> MlpRecipe {
        match self {
            Recipe::Auto => MlpRecipe::automatic(data),
            Recipe::Paper => MlpRecipe::paper(data),
        }
    }

    /// The recipe's training schedule, which does not depend on the data.
    pub fn params(self) -> TrainParams {
        match self {
            Recipe::Auto => TrainParams {
                method: Method::AdamLm,
                adam_epochs: 30,
                lm_epochs: 1000,
                max_fail: 8,
                curvature_samples: Some(10_000),
                time_limit_s: Some(15.0 * 60.0),
                ..TrainParams::default()
            },
            Recipe::Paper => TrainParams::default(),
        }
    }

    /// Samples to babble when there is no data set.
    pub fn samples(self) -> usize {
        140_000
    }
}

/// How the joints enter an MLP, chosen for the data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EncodingChoice {
    /// (sin, cos) for a revolute joint whose data span a full turn, linear otherwise
    /// ([`wrapping_encoding`]).
    Auto,
    /// Every joint scaled linearly (the paper's).
    Linear,
    /// (sin, cos) for every revolute joint (unit rad; a joint of unknown unit counts as one).
    Periodic,
}

impl EncodingChoice {
    /// One encoding per joint of `data`.
    pub fn for_data(self, data: &Dataset) -> Vec<JointEncoding> {
        match self {
            EncodingChoice::Auto => wrapping_encoding(data),
            EncodingChoice::Linear => vec![JointEncoding::Linear; data.n_joints()],
            EncodingChoice::Periodic => {
                let mut e: Vec<JointEncoding> = data
                    .meta
                    .joint_units
                    .iter()
                    .map(|u| match u.as_str() {
                        "rad" => JointEncoding::Periodic,
                        _ => JointEncoding::Linear,
                    })
                    .collect();
                e.resize(data.n_joints(), JointEncoding::Periodic);
                e
            }
        }
    }
}

/// The default split of `n` samples: 5/7 to train, 1/7 to validate, 1/7 to test (rounded down).
pub fn default_split(n: usize) -> SplitSizes {
    SplitSizes {
        train: n * 5 / 7,
        val: n / 7,
        test: n / 7,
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
    meta.training = mlp_training(data, split, params, &state);
    Ok((Schema::mlp_schema(net, meta), state, prepared))
}

/// The training record of an MLP learnt on `data`: the one writer for [`fit`] and the
/// command line's `train`, which adds its own details (the data's description, checkpoints).
pub fn mlp_training(
    data: &Dataset,
    split: SplitSizes,
    params: &TrainParams,
    state: &TrainState,
) -> Training {
    let mut t = Training::new(SchemaKind::Mlp, &data.meta);
    t.history = state.history.clone();
    t.record("split", serde_json::json!(split));
    t.record("params", serde_json::json!(params));
    t.record("epochs", serde_json::json!(state.history.len()));
    t.record("stop_reason", serde_json::json!(state.stop_reason));
    t.record("train_seconds", serde_json::json!(state.elapsed_s));
    t
}

/// What the chain schema is told about the data's body: each joint's kind (from its unit: rad
/// rotates, m translates) and, when the description is known, which joints carry each point
/// (otherwise every joint carries every point).
pub fn chain_shape(data: &Dataset, description: Option<&Chain>) -> Result<ChainShape> {
    let kinds = data
        .meta
        .joint_units
        .iter()
        .zip(&data.meta.joints)
        .map(|(u, j)| match u.as_str() {
            "rad" => Ok(UnitKind::Revolute),
            "m" => Ok(UnitKind::Prismatic),
            other => Err(Error::Invalid(format!(
                "joint '{j}' has unit '{other}', not rad (a rotation) or m (a translation)"
            ))),
        })
        .collect::<Result<Vec<_>>>()?;
    if kinds.len() != data.n_joints() {
        return Err(Error::Invalid(format!(
            "the data list {} joint units for {} joints",
            kinds.len(),
            data.n_joints()
        )));
    }
    let moved_by = match description {
        Some(chain) => {
            check_data_chain(data, chain)?;
            ChainSchema::of_chain(chain)?
                .effectors
                .iter()
                .map(|e| e.moved_by)
                .collect()
        }
        None => vec![kinds.len(); data.meta.points.len()],
    };
    Ok(ChainShape { kinds, moved_by })
}

/// The data's joints and points are the chain's, in order.
fn check_data_chain(data: &Dataset, chain: &Chain) -> Result<()> {
    let joints: Vec<&str> = chain.joint_names().collect();
    let points: Vec<&str> = chain.point_names().collect();
    if data.meta.joints != joints || data.meta.points != points {
        return Err(Error::Invalid(format!(
            "the data's joints [{}] and points [{}] are not chain '{}''s [{}] and [{}]",
            data.meta.joints.join(", "),
            data.meta.points.join(", "),
            chain.name(),
            joints.join(", "),
            points.join(", ")
        )));
    }
    Ok(())
}

/// Learn a kinematic-chain schema from the whole data set (it has few numbers, so no data are
/// held out for early stopping). `description` gives which joints carry each point and, with
/// `warm_start`, a start from the robot's description.
pub fn fit_chain_schema(
    data: &Dataset,
    description: Option<&Chain>,
    warm_start: bool,
    params: &ChainFitParams,
    progress: &mut dyn FnMut(&StartReport, usize) -> bool,
) -> Result<(Schema, ChainFit)> {
    fit_chain_schema_with(data, description, warm_start, params, None, None, progress)
}

/// [`fit_chain_schema`], MAP under the description's prior when a tolerance is given (then the
/// description is needed, and the fit starts from it moved onto the looks, with no random
/// start), and each sighting weighed by its covariance when `noise` gives one per point of
/// every sample (9 values each, m², row-major: [`crate::schema::chain_fit::sighting_weights`]).
pub fn fit_chain_schema_with(
    data: &Dataset,
    description: Option<&Chain>,
    warm_start: bool,
    params: &ChainFitParams,
    tolerance: Option<&Tolerance>,
    noise: Option<&[f64]>,
    progress: &mut dyn FnMut(&StartReport, usize) -> bool,
) -> Result<(Schema, ChainFit)> {
    if data.is_empty() {
        return Err(Error::Invalid("the data set has no samples".into()));
    }
    if let Some(c) = noise
        && c.len() != 3 * data.x.len()
    {
        return Err(Error::Invalid(format!(
            "{} covariance values for {} sightings; each takes 9",
            c.len(),
            data.x.len() / 3
        )));
    }
    let weights = noise.map(super::chain_fit::sighting_weights).transpose()?;
    let shape = chain_shape(data, description)?;
    let warm = match (warm_start, description) {
        (true, Some(c)) => Some(ChainSchema::of_chain(c)?),
        (true, None) => {
            return Err(Error::Invalid(
                "a warm start needs the robot's description (name the robot or its URDF)".into(),
            ));
        }
        (false, _) => None,
    };
    let prior = match (tolerance, description) {
        (Some(t), Some(c)) => Some(DescriptionPrior::new(c, t)?),
        (Some(_), None) => {
            return Err(Error::Invalid(
                "a prior from the description needs the robot's description (name the robot or \
                 its URDF)"
                    .into(),
            ));
        }
        (None, _) => None,
    };
    let obs = Observations {
        q: &data.q,
        x: &data.x,
        weights: weights.as_deref(),
    };
    let fit = match &prior {
        Some(p) => {
            let fit = fit_chain_map(obs, warm.as_ref(), params, p)?;
            for (k, r) in fit.starts.iter().enumerate() {
                progress(r, k + 1);
            }
            fit
        }
        None => fit_chain(&shape, obs, warm.as_ref(), params, progress)?,
    };
    let mut meta = meta_for(data);
    let t = &mut meta.training;
    *t = Training::new(SchemaKind::Chain, &data.meta);
    t.record("params", serde_json::json!(params));
    t.record("warm_start", serde_json::json!(warm_start));
    if let Some(tol) = tolerance {
        t.record("prior_tolerance", serde_json::json!(tol));
    }
    t.record("train_rmse_mm", serde_json::json!(fit.train_rmse_mm));
    t.record("starts", serde_json::json!(fit.starts));
    t.record("train_seconds", serde_json::json!(fit.elapsed_s));
    // Too few looks for a noise estimate leave the schema without a posterior, not unlearnt.
    if let Some(c) = noise {
        t.record("sighting_noise_rms_mm", serde_json::json!(rms_sigma_mm(c)));
    }
    if let Ok(p) = super::uncertainty::Posterior::of_fit_with(&fit.schema, obs, prior.as_ref()) {
        t.record(
            super::uncertainty::POSTERIOR_KEY,
            serde_json::json!(p.record()),
        );
    }
    Ok((
        Schema {
            map: SchemaMap::Chain(fit.schema.clone()),
            meta,
        },
        fit,
    ))
}

/// [`fit_chain_schema`] with the default settings, no warm start and no progress: a
/// kinematic-chain schema of the data.
pub fn chain_schema_of(data: &Dataset, description: Option<&Chain>) -> Result<Schema> {
    chain_schema_of_sightings(data, None, description)
}

/// [`chain_schema_of`], each sighting weighed by its covariance where `noise` gives them
/// ([`fit_chain_schema_with`]).
pub fn chain_schema_of_sightings(
    data: &Dataset,
    noise: Option<&[f64]>,
    description: Option<&Chain>,
) -> Result<Schema> {
    Ok(fit_chain_schema_with(
        data,
        description,
        false,
        &ChainFitParams::default(),
        None,
        noise,
        &mut |_, _| true,
    )?
    .0)
}

/// The root-mean-square σ per axis of sightings' covariances (mm).
fn rms_sigma_mm(noise: &[f64]) -> f64 {
    let traces: f64 = noise.chunks_exact(9).map(|c| c[0] + c[4] + c[8]).sum();
    (traces / (3 * (noise.len() / 9).max(1)) as f64).sqrt() * 1e3
}

/// A hybrid schema: the chain schema of the data, then an MLP (`hidden`, tanh) learnt on what
/// the chain leaves over its inliers (80/10/10 split), by `params`.
pub fn hybrid_schema_of(
    data: &Dataset,
    description: Option<&Chain>,
    hidden: &[usize],
    params: &TrainParams,
    observer: &mut dyn Observer,
) -> Result<Schema> {
    let chain_schema = chain_schema_of(data, description)?;
    let chain = chain_schema.chain_schema()?.clone();
    let keep = super::chain_fit::inliers(&chain, &data.q, &data.x);
    let (n, m) = (data.n_joints(), data.n_outputs());
    let mut residual = data.clone();
    residual.q.clear();
    residual.x.clear();
    let mut ws = chain.workspace();
    let mut x = vec![0.0; m];
    for (i, ok) in keep.iter().enumerate() {
        if !ok {
            continue;
        }
        let q = &data.q[i * n..(i + 1) * n];
        chain.forward(&mut ws, q, &mut x);
        residual.q.extend_from_slice(q);
        residual.x.extend(
            data.x[i * m..(i + 1) * m]
                .iter()
                .zip(&x)
                .map(|(a, b)| a - b),
        );
    }
    residual.meta.samples = residual.q.len() / n;
    let total = residual.len();
    if total < 20 {
        return Err(Error::Invalid(format!(
            "a hybrid schema needs at least 20 inlier samples for its residual, the data give {total}"
        )));
    }
    let split = SplitSizes {
        train: total * 8 / 10,
        val: total / 10,
        test: total - total * 8 / 10 - total / 10,
    };
    let (net, state, _) = fit(
        &residual,
        split,
        hidden,
        &[Activation::Tanh],
        params,
        observer,
    )?;
    let mut meta = chain_schema.meta.clone();
    meta.training.kind = Some(SchemaKind::Hybrid);
    meta.training.record(
        "residual",
        serde_json::json!({
            "hidden": hidden,
            "params": params,
            "epochs": state.history.len(),
            "train_seconds": state.elapsed_s,
            "inliers": total,
        }),
    );
    Ok(Schema {
        map: SchemaMap::Hybrid(super::hybrid::HybridSchema {
            chain,
            residual: net.mlp()?.clone(),
        }),
        meta,
    })
}
