//! `bodyschema train`: parses the flags into the library's settings ([`bodyschema::schema::learn`]),
//! draws its progress and prints the summary line.

use std::path::PathBuf;

use anyhow::{Context, bail};
use bodyschema::kinematics::Chain;
use bodyschema::schema::eval::ErrorStats;
use bodyschema::schema::fit::{EncodingChoice, Recipe};
use bodyschema::schema::learn::{
    self, ChainSettings, Event, HybridSettings, KindSettings, LearnRequest, Learnt, LearntDetails,
    MlpSettings,
};
use bodyschema::schema::source::{Babbling, DataSource};
use bodyschema::schema::train::{Damping, Method, MuUpdate, SplitSizes};
use bodyschema::schema::{Activation, Schema, SchemaKind};
use indicatif::{ProgressBar, ProgressStyle};

use super::robot::RobotArgs;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub robot: RobotArgs,
    /// Learn from this data set (written by `bodyschema babble`, or any CSV of that layout);
    /// without it, babble the robot's chain on the fly (--samples, --babble-seed).
    #[arg(long, value_name = "CSV")]
    pub data: Option<PathBuf>,
    /// What to learn: chain (the kinematic-chain schema: the body's joints with learnt axes and
    /// points, valid over the whole joint range), mlp (the paper's network) or hybrid (a chain
    /// schema plus a small MLP of what it leaves, e.g. an elastic sag; 1 min by default).
    #[arg(long, default_value = "chain")]
    pub kind: String,
    /// Samples to babble when no --data is given [default: 2,000 for a chain, 5,000 for a
    /// hybrid, 140,000 for an MLP].
    #[arg(long)]
    pub samples: Option<usize>,
    /// Chain: random initialisations at most (tried until two agree on the best fit).
    #[arg(long, default_value_t = 48)]
    pub starts: usize,
    /// Chain: also start from the robot's description (its joint axes and origins).
    #[arg(long)]
    pub warm_start: bool,
    /// Chain: MAP under the description's prior, the robot within these tolerances of it.
    #[command(flatten)]
    pub tolerance: super::babble::ToleranceArgs,
    #[arg(long, default_value_t = 1)]
    pub babble_seed: u64,
    /// When babbling on the fly: also record three markers this far (m) along the hand point's
    /// frame axes (`<hand>+x`, `+y`, `+z`), so the schema learns the hand's orientation and
    /// takes pose goals. `reach --orientation` places them 0.1 m away: use 0.1 for it.
    #[arg(long, value_name = "LEVER_M")]
    pub pose_markers: Option<f64>,
    /// When babbling on the fly (see `babble --box-mm`).
    #[command(flatten)]
    pub workspace: super::babble::BoxArgs,
    /// When babbling on the fly (see `babble --ranges-deg`).
    #[command(flatten)]
    pub ranges: super::babble::RangeArgs,
    /// train,validation,test sample counts drawn at random from the data (default: 5/7, 1/7, 1/7).
    #[arg(long, value_delimiter = ',')]
    pub split: Vec<usize>,
    /// MLP: where the settings not given come from: auto (chosen from the data: joints that
    /// turn a full circle as sin/cos, four sin layers 40 wide or wider, Adam then LM on a
    /// 10,000-sample JᵀJ, 15 min at most) or paper (48-55 tanh, LM over all samples, 100 epochs).
    #[arg(long, default_value = "auto")]
    pub recipe: String,
    /// Hidden layer sizes [default: the recipe's].
    #[arg(long, value_delimiter = ',')]
    pub hidden: Option<Vec<usize>>,
    /// Hidden activation: tanh, logistic or sin, one for all hidden layers or one per layer
    /// (e.g. sin,tanh); the output layer is linear [default: the recipe's].
    #[arg(long, value_delimiter = ',')]
    pub activation: Option<Vec<String>>,
    /// How the joints enter the MLP: auto (sin/cos for a revolute joint whose data span a full
    /// turn, linear otherwise), linear (the paper's) or periodic (sin/cos for every revolute
    /// joint) [default: the recipe's].
    #[arg(long)]
    pub encoding: Option<String>,
    /// Start from this schema's weights instead of a random initialisation (continue or
    /// fine-tune a schema): its layers, activations and scaling are kept, so --hidden and
    /// --activation must be left out; its robot, joints and outputs must be the data's.
    #[arg(long, value_name = "SCHEMA")]
    pub init: Option<PathBuf>,
    /// lm (Levenberg-Marquardt, the paper's), adam, or adam-lm (Adam warm start, then LM)
    /// [default: the recipe's].
    #[arg(long)]
    pub method: Option<String>,
    /// Levenberg-Marquardt epochs at most [default: the recipe's; 100 for a hybrid].
    #[arg(long)]
    pub epochs: Option<usize>,
    #[arg(long, default_value_t = 30)]
    pub adam_epochs: usize,
    /// Samples per epoch used for JᵀJ (a fresh random subset each epoch) [default: the
    /// recipe's; all for the paper's].
    #[arg(long)]
    pub curvature_samples: Option<usize>,
    /// LM steps per JᵀJ: the curvature is reused, the gradient is exact at every step.
    #[arg(long, default_value_t = 1)]
    pub steps_per_curvature: usize,
    /// Bend each LM step with its geodesic acceleration (Transtrum & Sethna 2012): over the
    /// training set, two more forward passes and a gradient pass per trial, one forward per step.
    #[arg(long)]
    pub geodesic: bool,
    /// Form JᵀJ in f64 throughout (default: f32 per chunk, summed in f64, about 1.6x faster).
    #[arg(long)]
    pub curvature_f64: bool,
    /// LM damping at the start (MATLAB trainlm's mu).
    #[arg(long, default_value_t = 1e-3)]
    pub mu_init: f64,
    /// Factor on the damping after an accepted step (in (0, 1]; --mu-update classic).
    #[arg(long, default_value_t = 0.1)]
    pub mu_dec: f64,
    /// Factor on the damping after a rejected step (> 1; --mu-update classic).
    #[arg(long, default_value_t = 10.0)]
    pub mu_inc: f64,
    /// How the damping follows each step: gain-ratio (from the actual over the predicted
    /// decrease, Nielsen's rule) or classic (×mu-dec / ×mu-inc, MATLAB trainlm; the shipped
    /// schemas were made with it).
    #[arg(long, default_value = "gain-ratio")]
    pub mu_update: String,
    /// LM damping: levenberg (μI, as MATLAB's trainlm) or marquardt (μ·diag(JᵀJ)).
    #[arg(long, default_value = "levenberg")]
    pub damping: String,
    /// Early stopping: epochs without a better validation error [default: the recipe's; 6 for
    /// a hybrid].
    #[arg(long)]
    pub max_fail: Option<usize>,
    /// Stop after this many minutes of training, keeping the best weights [default: the
    /// recipe's (15 for auto, none for paper); 1 for a hybrid].
    #[arg(long)]
    pub time_limit_min: Option<f64>,
    /// Seed of the weight initialisation, the split and the sampling.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output schema file (safetensors).
    #[arg(long, short)]
    pub out: PathBuf,
    /// Continue the run whose checkpoint is OUT.ckpt.
    #[arg(long)]
    pub resume: bool,
    /// Keep the checkpoint after a successful run.
    #[arg(long)]
    pub keep_checkpoint: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let kind = SchemaKind::parse(&a.kind).context("--kind")?;
    let settings = match kind {
        SchemaKind::Chain => KindSettings::Chain(chain_settings(&a)?),
        SchemaKind::Mlp => KindSettings::Mlp(mlp_settings(&a)?),
        SchemaKind::Hybrid => KindSettings::Hybrid(hybrid_settings(&a)?),
    };
    let request = LearnRequest {
        source: source(&a)?,
        settings,
        out: a.out.clone(),
        command: Some(super::command_line()),
    };
    let mut bar = Bar::default();
    let learnt = learn::learn(&request, &mut |e| bar.show(e))?;
    bar.clear();
    if let Some(line) = summary(&a.out, &learnt) {
        println!("{line}");
    }
    Ok(())
}

/// Where the data come from: the data set given, or the robot's chain babbled.
fn source(a: &Args) -> anyhow::Result<DataSource> {
    let named = a.robot.robot.is_some() || a.robot.urdf.is_some();
    match &a.data {
        Some(path) => {
            if a.samples.is_some() {
                bail!("--samples babbles a data set; it cannot be used with --data");
            }
            if a.pose_markers.is_some() {
                bail!("--pose-markers babbles the hand's markers; it cannot be used with --data");
            }
            Ok(DataSource::File {
                path: path.clone(),
                robot: if named { Some(a.robot.chain()?) } else { None },
            })
        }
        None => {
            if let Some(lever) = a.pose_markers
                && !(lever.is_finite() && lever > 1e-3 && lever <= 10.0)
            {
                bail!(
                    "--pose-markers {}: give a marker lever in (0.001, 10] m",
                    bodyschema::io::shown(lever)
                );
            }
            let chain = a.robot.chain()?;
            // Checked here for the flag's own message; the library converts the same numbers.
            a.workspace.aabb()?;
            let box_mm = match a.workspace.box_mm.as_slice() {
                [] => None,
                v => Some(<[f64; 6]>::try_from(v).expect("aabb() checked 6 values")),
            };
            Ok(DataSource::Babble(Babbling {
                ranges: a.ranges.ranges(&chain)?,
                points: a.robot.points.clone(),
                samples: a.samples,
                seed: a.babble_seed,
                box_mm,
                pose_markers_m: a.pose_markers,
                chain,
            }))
        }
    }
}

/// Refuse the flags that belong to other kinds of schema.
fn refuse(flags: &[(&str, bool)], why: impl Fn(&str) -> String) -> anyhow::Result<()> {
    match flags.iter().find(|(_, given)| *given) {
        Some((flag, _)) => bail!("{}", why(flag)),
        None => Ok(()),
    }
}

fn chain_settings(a: &Args) -> anyhow::Result<ChainSettings> {
    refuse(
        &[
            ("--hidden", a.hidden.is_some()),
            ("--activation", a.activation.is_some()),
            ("--init", a.init.is_some()),
            ("--resume", a.resume),
            ("--split", !a.split.is_empty()),
            ("--curvature-samples", a.curvature_samples.is_some()),
            ("--geodesic", a.geodesic),
            ("--encoding", a.encoding.is_some()),
            ("--method", a.method.is_some()),
            ("--epochs", a.epochs.is_some()),
            ("--max-fail", a.max_fail.is_some()),
            ("--recipe", a.recipe != "auto"),
        ],
        |flag| {
            format!("{flag} is a setting of the MLP (--kind mlp); a chain schema does not take it")
        },
    )?;
    Ok(ChainSettings {
        starts: a.starts,
        warm_start: a.warm_start,
        seed: a.seed,
        time_limit_min: a.time_limit_min,
        prior: a.tolerance.tolerance()?,
    })
}

fn hybrid_settings(a: &Args) -> anyhow::Result<HybridSettings> {
    if a.tolerance.given() {
        bail!("--tolerance-* are the chain schema's prior (--kind chain)");
    }
    refuse(
        &[
            ("--init", a.init.is_some()),
            ("--resume", a.resume),
            ("--split", !a.split.is_empty()),
            ("--activation", a.activation.is_some()),
            ("--encoding", a.encoding.is_some()),
            ("--method", a.method.is_some()),
            ("--recipe", a.recipe != "auto"),
        ],
        |flag| {
            format!(
                "{flag} is not a setting of the hybrid schema (its residual MLP is tanh with linear \
                 joints, trained by Adam then LM, split 80/10/10)"
            )
        },
    )?;
    let d = HybridSettings::default();
    Ok(HybridSettings {
        hidden: a.hidden.clone().unwrap_or(d.hidden),
        lm_epochs: a.epochs.unwrap_or(d.lm_epochs),
        adam_epochs: a.adam_epochs,
        max_fail: a.max_fail.unwrap_or(d.max_fail),
        curvature_samples: a.curvature_samples,
        time_limit_min: a.time_limit_min.unwrap_or(d.time_limit_min),
        seed: a.seed,
    })
}

fn mlp_settings(a: &Args) -> anyhow::Result<MlpSettings> {
    if a.warm_start {
        bail!("--warm-start is a setting of the chain schema (--kind chain)");
    }
    if a.tolerance.given() {
        bail!("--tolerance-* are the chain schema's prior (--kind chain)");
    }
    if let Some(path) = &a.init
        && (a.hidden.is_some() || a.activation.is_some() || a.encoding.is_some())
    {
        bail!(
            "--init takes the layers, activations and input encoding from {}: leave out \
             --hidden, --activation and --encoding",
            path.display()
        );
    }
    let split = match a.split.as_slice() {
        [] => None,
        &[train, val, test] => Some(SplitSizes { train, val, test }),
        v => bail!(
            "--split takes train,validation,test (3 numbers), got {}",
            v.len()
        ),
    };
    let recipe = one_of("recipe", &a.recipe, &RECIPES)?;
    let activations = a
        .activation
        .as_ref()
        .map(|act| act.iter().map(|s| Activation::parse(s)).collect())
        .transpose()?;
    let encoding = a
        .encoding
        .as_deref()
        .map(|e| one_of("encoding", e, &ENCODINGS))
        .transpose()?;
    let method = a
        .method
        .as_deref()
        .map(|m| one_of("method", m, &METHODS))
        .transpose()?;
    let damping = one_of("damping", &a.damping, &DAMPINGS)?;
    let settings = MlpSettings {
        recipe,
        split,
        hidden: a.hidden.clone(),
        activations,
        encoding,
        init: a.init.clone(),
        method,
        lm_epochs: a.epochs,
        adam_epochs: a.adam_epochs,
        curvature_samples: a.curvature_samples,
        steps_per_curvature: a.steps_per_curvature,
        geodesic_acceleration: a.geodesic,
        curvature_f64: a.curvature_f64,
        mu_init: a.mu_init,
        mu_dec: a.mu_dec,
        mu_inc: a.mu_inc,
        mu_update: MuUpdate::parse(&a.mu_update).context("--mu-update")?,
        damping,
        max_fail: a.max_fail,
        time_limit_min: a.time_limit_min,
        seed: a.seed,
        resume: a.resume,
        keep_checkpoint: a.keep_checkpoint,
    };
    if settings.total_epochs() == 0 {
        bail!(
            "--epochs 0 (and --adam-epochs 0 for adam) would write an untrained schema; give at least 1"
        );
    }
    Ok(settings)
}

/// The progress bar of a chain fit's starts or an MLP's epochs, and the lines around it.
#[derive(Default)]
struct Bar {
    bar: Option<ProgressBar>,
    best_mm: f64,
}

impl Bar {
    fn show(&mut self, e: Event) -> bool {
        match e {
            Event::ChainBegins {
                data,
                joints,
                starts,
                min_starts,
            } => {
                let pb = ProgressBar::new(starts as u64);
                pb.set_style(
                    ProgressStyle::with_template(
                        "{bar:30} start {pos}/{len} (at least {prefix}, until two agree) {msg} [{elapsed} elapsed, ~{eta} left]",
                    )
                    .expect("template"),
                );
                pb.set_prefix(min_starts.to_string());
                eprintln!("learning a kinematic-chain schema of {joints} joints from {data}");
                self.best_mm = f64::INFINITY;
                self.bar = Some(pb);
            }
            Event::ChainStart { report, done } => {
                self.best_mm = self.best_mm.min(
                    report
                        .train_rmse_mm
                        .or(report.screen_rmse_mm)
                        .unwrap_or(f64::INFINITY),
                );
                if let Some(pb) = &self.bar {
                    pb.set_position(done as u64);
                    pb.set_message(format!("best {} mm", mm(self.best_mm)));
                }
            }
            Event::HybridBegins { data, hidden } => eprintln!(
                "learning a hybrid schema (chain + residual MLP {}) from {data}",
                dashed(hidden)
            ),
            Event::MlpResumed {
                checkpoint,
                epochs,
                elapsed_s,
            } => eprintln!(
                "resuming {} after {epochs} epochs ({elapsed_s:.0} s)",
                checkpoint.display()
            ),
            Event::MlpBegins {
                data,
                method,
                layers,
                periodic_joints,
                split,
                params,
                total_epochs,
                done_epochs,
            } => {
                let pb = ProgressBar::new(total_epochs as u64);
                pb.set_style(
                    ProgressStyle::with_template(
                        "{bar:30} epoch {pos}/{len} {msg} [{elapsed} elapsed, ~{eta} left]",
                    )
                    .expect("template"),
                );
                pb.set_position(done_epochs as u64);
                eprintln!(
                    "training {method:?} network {} ({periodic_joints} joints as sin/cos) on {data} (train/val/test {}/{}/{}), {params} parameters",
                    dashed(layers),
                    split.train,
                    split.val,
                    split.test,
                );
                self.bar = Some(pb);
            }
            Event::Epoch { record: r, done } => {
                let line = format!(
                    "epoch {:>3} {:<4} train {:8.4} mm  val {:8.4} mm  test {:8.4} mm  mu {:8.1e}  {:6.1} s{}",
                    r.epoch,
                    r.phase,
                    r.train_rmse_mm,
                    r.val_rmse_mm,
                    r.test_rmse_mm,
                    r.mu,
                    r.seconds,
                    r.curvature_gflops
                        .map_or(String::new(), |g| format!("  JtJ {g:.1} GFLOP/s"))
                );
                match &self.bar {
                    Some(pb) => {
                        pb.suspend(|| eprintln!("{line}"));
                        pb.set_position(done as u64);
                        pb.set_message(format!("val {:.4} mm, mu {:.0e}", r.val_rmse_mm, r.mu));
                    }
                    None => eprintln!("{line}"),
                }
            }
            Event::Fitted => self.clear(),
        }
        true
    }

    fn clear(&mut self) {
        if let Some(pb) = self.bar.take() {
            pb.finish_and_clear();
        }
    }
}

/// Layer sizes as `10-48-55-3`.
fn dashed(sizes: &[usize]) -> String {
    sizes
        .iter()
        .map(|s| s.to_string())
        .collect::<Vec<_>>()
        .join("-")
}

/// The summary line printed when the schema is written (none for an MLP without an epoch).
fn summary(out: &std::path::Path, l: &Learnt) -> Option<String> {
    Some(match &l.details {
        LearntDetails::Chain {
            fit,
            agreeing_starts,
        } => format!(
            "{}: kinematic-chain schema, {} numbers; train RMSE {} mm; {}; {} starts ({} at the best screened fit); {:.1} s",
            out.display(),
            l.schema.n_params(),
            mm(fit.train_rmse_mm),
            score_line(l.score.as_ref(), l.in_ranges),
            fit.starts.len(),
            agreeing_starts,
            l.seconds
        ),
        LearntDetails::Hybrid => format!(
            "{}: {}; {}; {:.1} s",
            out.display(),
            l.schema.summary(),
            match &l.score {
                Some(w) => format!(
                    "RMSE against the description's kinematics {} mm (max {} mm, 20,000 fresh postures)",
                    mm(w.rmse_mm),
                    mm(w.max_mm)
                ),
                None => "no description to test against".to_string(),
            },
            l.seconds
        ),
        LearntDetails::Mlp {
            state,
            best,
            session_s,
        } => match best {
            Some(b) => format!(
                "{}: best epoch {} — RMSE train {:.4} mm, validation {:.4} mm, test {:.4} mm; {}; {} epochs, {:.1} s ({}), this run {:.1} s",
                out.display(),
                b.epoch,
                b.train_rmse_mm,
                b.val_rmse_mm,
                b.test_rmse_mm,
                score_line(l.score.as_ref(), l.in_ranges),
                state.history.len(),
                state.elapsed_s,
                state.stop_reason,
                session_s
            ),
            None => return None,
        },
    })
}

/// The summary line's error against the description over the data's ranges.
fn score_line(score: Option<&ErrorStats>, in_ranges: bool) -> String {
    match score {
        Some(w) => format!(
            "RMSE against the description's kinematics over {} {} mm (max {} mm, 20,000 fresh postures)",
            if in_ranges {
                "its babbling ranges"
            } else {
                "the whole joint range"
            },
            mm(w.rmse_mm),
            mm(w.max_mm)
        ),
        None => "no description to test against".to_string(),
    }
}

/// A length in mm with four decimals, or in scientific notation below 0.001 mm.
fn mm(v: f64) -> String {
    if v != 0.0 && v.abs() < 1e-3 {
        format!("{v:.1e}")
    } else {
        format!("{v:.4}")
    }
}

/// Chain a schema drives: the built-in robot and chain its metadata names, with its points.
pub fn chain_of(
    schema: &Schema,
    file: &std::path::Path,
    robot: &RobotArgs,
) -> anyhow::Result<Chain> {
    let chain = if robot.robot.is_some() || robot.urdf.is_some() {
        robot.chain()?
    } else {
        learn::described_chain(schema).with_context(|| {
            format!(
                "schema {}: its metadata names robot '{}', chain '{}'; give the robot on the \
                 command line (a built-in name, or --urdf with --base and --tip) to use it",
                file.display(),
                schema.meta.robot,
                schema.meta.chain
            )
        })?
    };
    let pts = schema.points();
    let pts: Vec<&str> = pts.iter().map(String::as_str).collect();
    Ok(chain.with_points(&pts)?)
}

/// The names `--recipe`, `--encoding`, `--method` and `--damping` take.
const RECIPES: [(&str, Recipe); 2] = [("auto", Recipe::Auto), ("paper", Recipe::Paper)];
const ENCODINGS: [(&str, EncodingChoice); 3] = [
    ("auto", EncodingChoice::Auto),
    ("linear", EncodingChoice::Linear),
    ("periodic", EncodingChoice::Periodic),
];
const METHODS: [(&str, Method); 3] = [
    ("lm", Method::Lm),
    ("adam", Method::Adam),
    ("adam-lm", Method::AdamLm),
];
const DAMPINGS: [(&str, Damping); 2] = [
    ("levenberg", Damping::Levenberg),
    ("marquardt", Damping::Marquardt),
];

/// The choice `value` names among `choices` (name, choice); an unknown name is an error that
/// names `--flag` and the names it takes.
fn one_of<T: Clone>(flag: &str, value: &str, choices: &[(&str, T)]) -> anyhow::Result<T> {
    match choices.iter().find(|(name, _)| *name == value) {
        Some((_, c)) => Ok(c.clone()),
        None => {
            let names: Vec<&str> = choices.iter().map(|(name, _)| *name).collect();
            bail!("unknown --{flag} '{value}' ({})", names.join(", "))
        }
    }
}
