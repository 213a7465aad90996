//! Learning a schema end to end, as `bodyschema train` does: the data (babbled or read), the
//! kind's settings and defaults, the fit (chain, MLP with checkpoints and resume, or hybrid),
//! the score against the robot's description and the training record, then the schema file.
//! Progress is reported through a callback, so a caller can draw it and stop a run.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::chain_fit::{ChainFit, StartReport};
use super::checkpoint::{self, RunIdentity, data_hash};
use super::eval::{ErrorStats, evaluate};
use super::file::{Schema, SchemaMap};
use super::fit::{
    default_split, encoded_network_for, fit_chain_schema_with, hybrid_schema_of, meta_for,
    mlp_training,
};
use super::mlp::{JointEncoding, Network};
pub use super::settings::{ChainSettings, HybridSettings, KindSettings, MlpSettings};
use super::source::{DataSource, LearningData};
use super::train::{EpochRecord, Method, Prepared, SplitSizes, TrainParams, TrainState, train};
use crate::error::{Error, Result};
use crate::kinematics::Chain;

/// Fresh postures the learnt schema is scored on against the robot's description.
pub const SCORE_SAMPLES: usize = 20_000;
/// Seed of those postures (apart from any babbling seed).
pub const SCORE_SEED: u64 = 1_000_003;

/// A whole learning run: data, kind, output file.
#[derive(Debug, Clone)]
pub struct LearnRequest {
    /// Where the data come from.
    pub source: DataSource,
    /// What to learn and how.
    pub settings: KindSettings,
    /// The schema file to write (safetensors); an MLP's checkpoint is
    /// [`checkpoint_path`]`(out)`.
    pub out: PathBuf,
    /// The command line recorded in the schema's training record.
    pub command: Option<String>,
}

/// The checkpoint of an MLP run writing `out`: `OUT.ckpt`.
pub fn checkpoint_path(out: &Path) -> PathBuf {
    let mut s = out.as_os_str().to_owned();
    s.push(".ckpt");
    PathBuf::from(s)
}

/// What a learning run reports while it runs. The callback returns `false` to stop: a chain fit
/// tries no more starts, an MLP keeps its best weights so far (its checkpoint is written first).
#[derive(Debug)]
pub enum Event<'a> {
    /// A chain fit begins.
    ChainBegins {
        /// What the data are.
        data: &'a str,
        /// Joints of the data.
        joints: usize,
        /// Starts at most (random ones, plus the description's with a warm start).
        starts: usize,
        /// Random starts at least before two agreeing ones end the search.
        min_starts: usize,
    },
    /// A chain fit's start ended.
    ChainStart {
        /// How it ended.
        report: &'a StartReport,
        /// Starts done so far.
        done: usize,
    },
    /// A hybrid schema begins.
    HybridBegins {
        /// What the data are.
        data: &'a str,
        /// The residual MLP's hidden widths.
        hidden: &'a [usize],
    },
    /// An MLP run continues from its checkpoint.
    MlpResumed {
        /// The checkpoint.
        checkpoint: &'a Path,
        /// Epochs it had done.
        epochs: usize,
        /// Training time it had spent (s).
        elapsed_s: f64,
    },
    /// An MLP's training begins.
    MlpBegins {
        /// What the data are.
        data: &'a str,
        /// The optimiser.
        method: Method,
        /// Layer sizes `[inputs, hidden..., outputs]`.
        layers: &'a [usize],
        /// Joints entering as (sin, cos).
        periodic_joints: usize,
        /// The split.
        split: SplitSizes,
        /// Weights and biases.
        params: usize,
        /// Epochs at most.
        total_epochs: usize,
        /// Epochs already done (a resumed run).
        done_epochs: usize,
    },
    /// An MLP epoch ended (its checkpoint is written right after).
    Epoch {
        /// The epoch's errors.
        record: &'a EpochRecord,
        /// Epochs done so far.
        done: usize,
    },
    /// The fit is over; the schema is scored and written next.
    Fitted,
}

/// What a run learnt, beside the schema.
#[derive(Debug, Clone)]
pub enum LearntDetails {
    /// A chain fit.
    Chain {
        /// Every start, the best fit and its error.
        fit: ChainFit,
        /// Starts whose screened error agreed with the best one's.
        agreeing_starts: usize,
    },
    /// An MLP's training.
    Mlp {
        /// The trainer's final state (history, stop reason, time).
        state: TrainState,
        /// The epoch of the best validation error (the weights kept).
        best: Option<EpochRecord>,
        /// Wall time of this session's training, scoring and writing (s; a resumed run's
        /// earlier sessions are in `state.elapsed_s`).
        session_s: f64,
    },
    /// A hybrid schema.
    Hybrid,
}

/// A learnt schema, written, with its scores.
#[derive(Debug, Clone)]
pub struct Learnt {
    /// The schema as written.
    pub schema: Schema,
    /// What the data were, in words.
    pub data_description: String,
    /// Whether the data were babbled in joint sub-ranges (so the score covers those, not the
    /// whole joint range).
    pub in_ranges: bool,
    /// Error against the robot's description on [`SCORE_SAMPLES`] fresh postures (of the
    /// data's ranges), when the description is known.
    pub score: Option<ErrorStats>,
    /// Wall time of the whole run (s).
    pub seconds: f64,
    /// What the kind's fit reports.
    pub details: LearntDetails,
}

/// Learn a schema as the request says, write it to `request.out`, and remove an MLP's
/// checkpoint unless it is kept. Settings are checked before any data are made.
pub fn learn(request: &LearnRequest, progress: &mut dyn FnMut(Event) -> bool) -> Result<Learnt> {
    let t0 = Instant::now();
    request.settings.validate()?;
    let data = request.source.load(request.settings.default_samples())?;
    let ckpt = checkpoint_path(&request.out);
    let (mut schema, details, session_start) = match &request.settings {
        KindSettings::Chain(c) => {
            let (schema, fit, agreeing) = learn_chain(&data, c, progress)?;
            (
                schema,
                LearntDetails::Chain {
                    fit,
                    agreeing_starts: agreeing,
                },
                t0,
            )
        }
        KindSettings::Hybrid(h) => (learn_hybrid(&data, h, progress)?, LearntDetails::Hybrid, t0),
        KindSettings::Mlp(m) => {
            let run = learn_mlp(&data, m, Some(&ckpt), progress)?;
            (
                run.schema,
                LearntDetails::Mlp {
                    state: run.state,
                    best: run.best,
                    session_s: 0.0,
                },
                run.started,
            )
        }
    };
    let score = score_and_record(&mut schema, &data, request.command.clone())?;
    schema.save(&request.out)?;
    let mut details = details;
    if let LearntDetails::Mlp { session_s, .. } = &mut details {
        if let KindSettings::Mlp(m) = &request.settings
            && !m.keep_checkpoint
        {
            // The schema is written: the checkpoint has nothing more to give.
            let _ = std::fs::remove_file(&ckpt);
        }
        *session_s = session_start.elapsed().as_secs_f64();
    }
    Ok(Learnt {
        schema,
        data_description: data.description.clone(),
        in_ranges: data.data.meta.joint_ranges.is_some(),
        score,
        seconds: t0.elapsed().as_secs_f64(),
        details,
    })
}

/// Score `schema` against the data's description over [`SCORE_SAMPLES`] fresh postures (when
/// there is a description) and record the score, the data and the command line in its metadata.
pub fn score_and_record(
    schema: &mut Schema,
    data: &LearningData,
    command: Option<String>,
) -> Result<Option<ErrorStats>> {
    let score = data
        .body
        .as_ref()
        .map(|chain| evaluate(schema, chain, SCORE_SAMPLES, SCORE_SEED, None))
        .transpose()?;
    let t = &mut schema.meta.training;
    t.data = Some(data.description.clone());
    t.command = command;
    t.record(
        "whole_range_rmse_mm",
        serde_json::json!(score.as_ref().map(|w| w.rmse_mm)),
    );
    t.pose_markers_m = data.pose_markers_m;
    Ok(score)
}

/// Fit a kinematic-chain schema: the schema (not yet scored), the fit, and how many starts
/// agreed with the best screened one.
pub fn learn_chain(
    data: &LearningData,
    settings: &ChainSettings,
    progress: &mut dyn FnMut(Event) -> bool,
) -> Result<(Schema, ChainFit, usize)> {
    settings.validate()?;
    let params = settings.fit_params();
    progress(Event::ChainBegins {
        data: &data.description,
        joints: data.data.n_joints(),
        starts: params.starts + usize::from(settings.warm_start),
        min_starts: params.min_starts,
    });
    let mut each = |r: &StartReport, k: usize| progress(Event::ChainStart { report: r, done: k });
    let (schema, fit) = fit_chain_schema_with(
        &data.data,
        data.body.as_ref(),
        settings.warm_start,
        &params,
        settings.prior.as_ref(),
        None,
        &mut each,
    )?;
    progress(Event::Fitted);
    let best_screen = fit
        .starts
        .iter()
        .filter_map(|s| s.screen_rmse_mm)
        .fold(f64::INFINITY, f64::min);
    let agreeing = fit
        .starts
        .iter()
        .filter(|s| {
            s.screen_rmse_mm
                .is_some_and(|e| e <= best_screen * params.agreement + 1e-9)
        })
        .count();
    Ok((schema, fit, agreeing))
}

/// Learn a hybrid schema (not yet scored).
pub fn learn_hybrid(
    data: &LearningData,
    settings: &HybridSettings,
    progress: &mut dyn FnMut(Event) -> bool,
) -> Result<Schema> {
    settings.validate()?;
    progress(Event::HybridBegins {
        data: &data.description,
        hidden: &settings.hidden,
    });
    let mut quiet = |_: &Network, _: &TrainState| -> Result<bool> { Ok(true) };
    let schema = hybrid_schema_of(
        &data.data,
        data.body.as_ref(),
        &settings.hidden,
        &settings.train_params(),
        &mut quiet,
    )?;
    progress(Event::Fitted);
    Ok(schema)
}

/// A trained MLP (not yet scored).
#[derive(Debug, Clone)]
pub struct MlpRun {
    /// The schema with the best weights and its training record.
    pub schema: Schema,
    /// The trainer's final state.
    pub state: TrainState,
    /// The epoch of the best validation error.
    pub best: Option<EpochRecord>,
    /// When this session's training began.
    pub started: Instant,
}

/// What an MLP is before training: its network, the prepared split and the run's identity.
#[derive(Debug, Clone)]
pub struct MlpPlan {
    /// The network to train (random, or the `init` schema's weights).
    pub net: Network,
    /// The split, scaled.
    pub prepared: Prepared,
    /// The split's sizes.
    pub split: SplitSizes,
    /// The trainer's parameters.
    pub params: TrainParams,
    /// What a checkpoint must agree on to be resumed.
    pub identity: RunIdentity,
    /// Hash of the `init` schema's weights, when there is one.
    pub init_hash: Option<String>,
}

/// Resolve the settings against the data: the split, the recipe with the settings given over
/// it, the network (random or from `init`), the trainer's parameters.
pub fn plan_mlp(data: &LearningData, settings: &MlpSettings) -> Result<MlpPlan> {
    settings.validate()?;
    let d = &data.data;
    let split = settings.split.unwrap_or_else(|| default_split(d.len()));
    let mut recipe = settings.recipe.for_data(d);
    if let Some(h) = &settings.hidden {
        recipe.hidden = h.clone();
    }
    if let Some(a) = &settings.activations {
        recipe.activations = a.clone();
    }
    if let Some(e) = settings.encoding {
        recipe.encoding = e.for_data(d);
    }
    let (net, prepared, init_hash) = match &settings.init {
        Some(path) => {
            let at = |e: Error| Error::Invalid(format!("--init {}: {e}", path.display()));
            let init = Schema::load(path)?;
            let want = meta_for(d);
            for (what, has, wanted) in [
                (
                    "robot",
                    vec![init.meta.robot.clone()],
                    vec![want.robot.clone()],
                ),
                ("joints", init.meta.joints.clone(), want.joints.clone()),
                ("outputs", init.meta.outputs.clone(), want.outputs.clone()),
            ] {
                if has != wanted {
                    return Err(Error::Invalid(format!(
                        "--init {}: the schema's {what} [{}] are not the data's [{}]",
                        path.display(),
                        has.join(", "),
                        wanted.join(", ")
                    )));
                }
            }
            let net = init.mlp().map_err(at)?.clone();
            let prepared = Prepared::split_scaled(
                d,
                split,
                settings.seed,
                Some((&net.input, &net.output)),
                &net.encoding,
            )
            .map_err(at)?;
            let hash = data_hash(net.params());
            (net, prepared, Some(hash))
        }
        None => {
            let net = encoded_network_for(
                d,
                &recipe.hidden,
                &recipe.activations,
                &recipe.encoding,
                settings.seed,
            )?;
            let prepared = Prepared::split_scaled(d, split, settings.seed, None, &recipe.encoding)?;
            (net, prepared, None)
        }
    };
    let params = settings.train_params(split.train);
    let identity = RunIdentity {
        params: params.clone(),
        layers: net.sizes(),
        activations: net
            .layers
            .iter()
            .map(|l| l.activation.name().to_string())
            .collect(),
        split,
        split_seed: settings.seed,
        data_hash: data_hash(d.q.iter().chain(&d.x).copied()),
        init: init_hash.clone(),
    };
    Ok(MlpPlan {
        net,
        prepared,
        split,
        params,
        identity,
        init_hash,
    })
}

/// Train an MLP as `settings` say, writing `checkpoint` after every epoch (and continuing from
/// it with `settings.resume`).
pub fn learn_mlp(
    data: &LearningData,
    settings: &MlpSettings,
    checkpoint: Option<&Path>,
    progress: &mut dyn FnMut(Event) -> bool,
) -> Result<MlpRun> {
    let plan = plan_mlp(data, settings)?;
    let MlpPlan {
        mut net,
        prepared,
        split,
        params,
        identity,
        init_hash,
    } = plan;
    let mut scaled = net.clone();
    scaled.input = prepared.input.clone();
    scaled.output = prepared.output.clone();
    // The checkpoint's schema: the network's shape and scaling; the weights come from the state.
    let template = Schema::mlp_schema(scaled, meta_for(&data.data));
    let mut state = match (settings.resume, checkpoint) {
        (true, Some(ckpt)) => {
            let (s, st) = checkpoint::load(ckpt, &identity)
                .map_err(|e| Error::Invalid(format!("resuming from {}: {e}", ckpt.display())))?;
            net = s.mlp()?.clone();
            progress(Event::MlpResumed {
                checkpoint: ckpt,
                epochs: st.history.len(),
                elapsed_s: st.elapsed_s,
            });
            st
        }
        (true, None) => {
            return Err(Error::Invalid(
                "resume: there is no checkpoint to resume from".into(),
            ));
        }
        (false, _) => TrainState::new(&net, &params),
    };
    let layers = net.sizes();
    progress(Event::MlpBegins {
        data: &data.description,
        method: params.method,
        layers: &layers,
        periodic_joints: net
            .encoding
            .iter()
            .filter(|&&e| e == JointEncoding::Periodic)
            .count(),
        split,
        params: net.n_params(),
        total_epochs: settings.total_epochs(),
        done_epochs: state.history.len(),
    });
    let started = Instant::now();
    let mut observer = |_: &Network, st: &TrainState| -> Result<bool> {
        let r = st.history.last().expect("an epoch");
        let go_on = progress(Event::Epoch {
            record: r,
            done: st.history.len(),
        });
        if let Some(ckpt) = checkpoint {
            checkpoint::save(ckpt, &template, st, &identity)?;
        }
        Ok(go_on)
    };
    if !state.finished {
        train(&mut net, &prepared, &params, &mut state, &mut observer)?;
    } else {
        net.set_params(&state.best_params);
    }
    progress(Event::Fitted);
    let best = state
        .history
        .iter()
        .rfind(|r| r.val_rmse_mm == state.best_val)
        .cloned();
    let mut schema = template;
    schema.map = SchemaMap::Mlp(net);
    let mut training = mlp_training(&data.data, split, &params, &state);
    training.data = Some(data.description.clone());
    training.record("split_seed", serde_json::json!(settings.seed));
    training.record(
        "init",
        serde_json::json!(settings.init.as_ref().map(|p| serde_json::json!({
            "schema": p.display().to_string(),
            "params_hash": init_hash,
        }))),
    );
    training.record("best_epoch", serde_json::json!(best));
    schema.meta.training = training;
    Ok(MlpRun {
        schema,
        state,
        best,
        started,
    })
}

/// The robot's description a schema drives when no robot is named: the built-in robot and chain
/// its metadata names (with the chain's own points).
pub fn described_chain(schema: &Schema) -> Result<Chain> {
    let model = crate::kinematics::builtin::load(&schema.meta.robot)?;
    Chain::named(model, &schema.meta.chain)
}
