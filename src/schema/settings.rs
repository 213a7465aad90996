//! The settings of each kind of schema `bodyschema train` learns, with its defaults and checks:
//! what [`super::learn`] runs.

use std::path::PathBuf;

use super::chain_fit::ChainFitParams;
use super::file::SchemaKind;
use super::fit::{EncodingChoice, Recipe};
use super::mlp::Activation;
use super::train::{Damping, Method, MuUpdate, SplitSizes, TrainParams};
use crate::error::{Error, Result};

/// Settings of a kinematic-chain schema fit.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainSettings {
    /// Random initialisations at most (default 48).
    pub starts: usize,
    /// Also start from the robot's description (needs it; default off).
    pub warm_start: bool,
    /// Seed of the random initialisations (default 1).
    pub seed: u64,
    /// Stop starting new initialisations after this many minutes (default none).
    pub time_limit_min: Option<f64>,
    /// The robot within these tolerances of its description: the fit is MAP under the
    /// description's prior (needs the description; default none, the looks alone).
    pub prior: Option<super::prior::Tolerance>,
}

impl Default for ChainSettings {
    fn default() -> Self {
        ChainSettings {
            starts: 48,
            warm_start: false,
            seed: 1,
            time_limit_min: None,
            prior: None,
        }
    }
}

impl ChainSettings {
    /// Samples babbled when the source does not say (2,000).
    pub const SAMPLES: usize = 2_000;

    /// The fit's parameters: the defaults with these settings.
    pub fn fit_params(&self) -> ChainFitParams {
        ChainFitParams {
            starts: self.starts,
            seed: self.seed,
            time_limit_s: self.time_limit_min.map(|m| m * 60.0),
            ..ChainFitParams::default()
        }
    }

    /// Check the settings, naming the one at fault.
    pub fn validate(&self) -> Result<()> {
        check_minutes(self.time_limit_min)?;
        if let Some(t) = &self.prior {
            t.validate()?;
        }
        self.fit_params().validate()
    }
}

/// Settings of a hybrid schema: the chain schema, then a small tanh MLP of its residual
/// (linear joints, Adam then Levenberg–Marquardt, split 80/10/10).
#[derive(Debug, Clone, PartialEq)]
pub struct HybridSettings {
    /// Hidden layer widths of the residual MLP (default 16, 16).
    pub hidden: Vec<usize>,
    /// Levenberg–Marquardt epochs at most (default 100).
    pub lm_epochs: usize,
    /// Adam epochs first (default 30).
    pub adam_epochs: usize,
    /// Early stopping: epochs without a better validation error (default 6).
    pub max_fail: usize,
    /// Samples per epoch for JᵀJ; `None`: all (default).
    pub curvature_samples: Option<usize>,
    /// Minutes of training at most (default 1).
    pub time_limit_min: f64,
    /// Seed of the weights, the split and the sampling (default 1).
    pub seed: u64,
}

impl Default for HybridSettings {
    fn default() -> Self {
        HybridSettings {
            hidden: vec![16, 16],
            lm_epochs: 100,
            adam_epochs: 30,
            max_fail: 6,
            curvature_samples: None,
            time_limit_min: 1.0,
            seed: 1,
        }
    }
}

impl HybridSettings {
    /// Samples babbled when the source does not say (5,000).
    pub const SAMPLES: usize = 5_000;

    /// The residual's training parameters.
    pub fn train_params(&self) -> TrainParams {
        TrainParams {
            method: Method::AdamLm,
            lm_epochs: self.lm_epochs,
            adam_epochs: self.adam_epochs,
            max_fail: self.max_fail,
            curvature_samples: self.curvature_samples,
            time_limit_s: Some(self.time_limit_min * 60.0),
            seed: self.seed,
            ..TrainParams::default()
        }
    }

    /// Check the settings, naming the one at fault.
    pub fn validate(&self) -> Result<()> {
        check_widths(&self.hidden)?;
        if self.curvature_samples == Some(0) {
            return Err(Error::Invalid(
                "curvature_samples = 0: give at least 1 (or none: all training samples)".into(),
            ));
        }
        check_minutes(Some(self.time_limit_min))
    }
}

/// Settings of an MLP schema. Those left `None` come from the recipe ([`Recipe::for_data`]).
#[derive(Debug, Clone, PartialEq)]
pub struct MlpSettings {
    /// Where the settings not given come from (default auto).
    pub recipe: Recipe,
    /// Train, validation and test sizes drawn at random; `None`: [`super::fit::default_split`].
    pub split: Option<SplitSizes>,
    /// Hidden layer widths.
    pub hidden: Option<Vec<usize>>,
    /// Hidden activations: one for all, or one per layer.
    pub activations: Option<Vec<Activation>>,
    /// How the joints enter the network.
    pub encoding: Option<EncodingChoice>,
    /// Start from this schema's weights, layers, activations and scaling (so `hidden`,
    /// `activations` and `encoding` must be `None`); its robot, joints and outputs must be the
    /// data's.
    pub init: Option<PathBuf>,
    /// The optimiser.
    pub method: Option<Method>,
    /// Levenberg–Marquardt epochs at most.
    pub lm_epochs: Option<usize>,
    /// Adam epochs (with `adam` or `adam-lm`; default 30).
    pub adam_epochs: usize,
    /// Samples per epoch for JᵀJ (a fresh random subset each epoch).
    pub curvature_samples: Option<usize>,
    /// LM steps per JᵀJ (default 1).
    pub steps_per_curvature: usize,
    /// Bend each LM step with its geodesic acceleration (default off).
    pub geodesic_acceleration: bool,
    /// Form JᵀJ in f64 throughout instead of f32 per chunk (default off).
    pub curvature_f64: bool,
    /// LM damping at the start (default 1e-3).
    pub mu_init: f64,
    /// Factor on the damping after an accepted step, in (0, 1] (classic update; default 0.1).
    pub mu_dec: f64,
    /// Factor on the damping after a rejected step, > 1 (classic update; default 10).
    pub mu_inc: f64,
    /// How the damping follows each step (default gain ratio).
    pub mu_update: MuUpdate,
    /// μI or μ·diag(JᵀJ) (default Levenberg).
    pub damping: Damping,
    /// Early stopping: epochs without a better validation error.
    pub max_fail: Option<usize>,
    /// Minutes of training at most, keeping the best weights.
    pub time_limit_min: Option<f64>,
    /// Seed of the weights, the split and the sampling (default 1).
    pub seed: u64,
    /// Continue the run whose checkpoint is beside the output (default off).
    pub resume: bool,
    /// Keep the checkpoint after a successful run (default off).
    pub keep_checkpoint: bool,
}

impl Default for MlpSettings {
    fn default() -> Self {
        MlpSettings {
            recipe: Recipe::Auto,
            split: None,
            hidden: None,
            activations: None,
            encoding: None,
            init: None,
            method: None,
            lm_epochs: None,
            adam_epochs: 30,
            curvature_samples: None,
            steps_per_curvature: 1,
            geodesic_acceleration: false,
            curvature_f64: false,
            mu_init: 1e-3,
            mu_dec: 0.1,
            mu_inc: 10.0,
            mu_update: MuUpdate::GainRatio,
            damping: Damping::Levenberg,
            max_fail: None,
            time_limit_min: None,
            seed: 1,
            resume: false,
            keep_checkpoint: false,
        }
    }
}

impl MlpSettings {
    /// The optimiser: the one given, else the recipe's.
    pub fn method(&self) -> Method {
        self.method.unwrap_or(self.recipe.params().method)
    }

    /// Levenberg–Marquardt epochs at most: the ones given, else the recipe's.
    pub fn lm_epochs(&self) -> usize {
        self.lm_epochs.unwrap_or(self.recipe.params().lm_epochs)
    }

    /// Epochs the method runs at most.
    pub fn total_epochs(&self) -> usize {
        match self.method() {
            Method::Lm => self.lm_epochs(),
            Method::Adam => self.adam_epochs,
            Method::AdamLm => self.adam_epochs + self.lm_epochs(),
        }
    }

    /// The trainer's parameters for a training set of `train_samples` (a JᵀJ subset as large as
    /// the training set is all of it).
    pub fn train_params(&self, train_samples: usize) -> TrainParams {
        let recipe = self.recipe.params();
        TrainParams {
            mu_update: self.mu_update,
            method: self.method(),
            damping: self.damping,
            lm_epochs: self.lm_epochs(),
            adam_epochs: self.adam_epochs,
            max_fail: self.max_fail.unwrap_or(recipe.max_fail),
            mu_init: self.mu_init,
            mu_dec: self.mu_dec,
            mu_inc: self.mu_inc,
            curvature_samples: self
                .curvature_samples
                .or(recipe.curvature_samples)
                .filter(|&c| c < train_samples),
            curvature_f32: !self.curvature_f64,
            steps_per_curvature: self.steps_per_curvature,
            geodesic_acceleration: self.geodesic_acceleration,
            time_limit_s: self
                .time_limit_min
                .map(|m| m * 60.0)
                .or(recipe.time_limit_s),
            seed: self.seed,
            ..TrainParams::default()
        }
    }

    /// Check the settings before any data are made, naming the one at fault.
    pub fn validate(&self) -> Result<()> {
        if self.total_epochs() == 0 {
            return Err(Error::Invalid(format!(
                "lm_epochs {} and adam_epochs {} with method {:?} would write an untrained \
                 schema; give at least 1 epoch",
                self.lm_epochs(),
                self.adam_epochs,
                self.method()
            )));
        }
        if let Some(s) = self.split
            && (s.train == 0 || s.val == 0 || s.test == 0)
        {
            return Err(Error::Invalid(format!(
                "split {}/{}/{} (train/val/test) needs at least one sample in each part",
                s.train, s.val, s.test
            )));
        }
        if let Some(h) = &self.hidden {
            check_widths(h)?;
        }
        if let (Some(h), Some(a)) = (&self.hidden, &self.activations) {
            super::fit::hidden_activations(h.len(), a)?;
        }
        if let Some(path) = &self.init
            && (self.hidden.is_some() || self.activations.is_some() || self.encoding.is_some())
        {
            return Err(Error::Invalid(format!(
                "init {}: the layers, activations and input encoding come from that schema; \
                 leave out hidden, activations and encoding",
                path.display()
            )));
        }
        if self.curvature_samples == Some(0) {
            return Err(Error::Invalid(
                "curvature_samples = 0: give at least 1 (or none: all training samples)".into(),
            ));
        }
        if self.steps_per_curvature == 0 {
            return Err(Error::Invalid(
                "steps_per_curvature = 0: give at least 1".into(),
            ));
        }
        if !(self.mu_init.is_finite() && self.mu_init > 0.0) {
            return Err(Error::Invalid(format!(
                "mu_init = {}: give a finite damping > 0",
                self.mu_init
            )));
        }
        if !(self.mu_dec > 0.0 && self.mu_dec <= 1.0) {
            return Err(Error::Invalid(format!(
                "mu_dec = {}: give a factor in (0, 1]",
                self.mu_dec
            )));
        }
        if !(self.mu_inc.is_finite() && self.mu_inc > 1.0) {
            return Err(Error::Invalid(format!(
                "mu_inc = {}: give a finite factor > 1",
                self.mu_inc
            )));
        }
        check_minutes(self.time_limit_min)
    }
}

/// Hidden widths: each at least 1.
fn check_widths(hidden: &[usize]) -> Result<()> {
    if let Some(i) = hidden.iter().position(|&w| w == 0) {
        return Err(Error::Invalid(format!(
            "hidden layer {} has width 0: give at least 1 unit",
            i + 1
        )));
    }
    Ok(())
}

/// A time limit: positive and finite.
fn check_minutes(m: Option<f64>) -> Result<()> {
    match m {
        Some(m) if !(m.is_finite() && m > 0.0) => Err(Error::Invalid(format!(
            "time_limit_min = {}: give a positive number of minutes",
            crate::io::shown(m)
        ))),
        _ => Ok(()),
    }
}

/// What to learn and how.
#[derive(Debug, Clone, PartialEq)]
pub enum KindSettings {
    /// A kinematic-chain schema.
    Chain(ChainSettings),
    /// The paper's MLP.
    Mlp(MlpSettings),
    /// A chain schema plus an MLP of its residual.
    Hybrid(HybridSettings),
}

impl KindSettings {
    /// The kind of schema these settings learn.
    pub fn kind(&self) -> SchemaKind {
        match self {
            KindSettings::Chain(_) => SchemaKind::Chain,
            KindSettings::Mlp(_) => SchemaKind::Mlp,
            KindSettings::Hybrid(_) => SchemaKind::Hybrid,
        }
    }

    /// The kind's default settings.
    pub fn default_for(kind: SchemaKind) -> KindSettings {
        match kind {
            SchemaKind::Chain => KindSettings::Chain(ChainSettings::default()),
            SchemaKind::Mlp => KindSettings::Mlp(MlpSettings::default()),
            SchemaKind::Hybrid => KindSettings::Hybrid(HybridSettings::default()),
        }
    }

    /// Samples babbled when the source does not say: 2,000 for a chain, 5,000 for a hybrid,
    /// the recipe's (140,000) for an MLP.
    pub fn default_samples(&self) -> usize {
        match self {
            KindSettings::Chain(_) => ChainSettings::SAMPLES,
            KindSettings::Mlp(m) => m.recipe.samples(),
            KindSettings::Hybrid(_) => HybridSettings::SAMPLES,
        }
    }

    /// Check the settings, naming the one at fault.
    pub fn validate(&self) -> Result<()> {
        match self {
            KindSettings::Chain(c) => c.validate(),
            KindSettings::Mlp(m) => m.validate(),
            KindSettings::Hybrid(h) => h.validate(),
        }
    }
}
