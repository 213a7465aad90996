use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use bodyschema::babble::{BabbleParams, Dataset, babble};
use bodyschema::kinematics::Chain;
use bodyschema::schema::chain_fit::{ChainFitParams, StartReport};
use bodyschema::schema::checkpoint::{self, RunIdentity, data_hash};
use bodyschema::schema::eval::evaluate;
use bodyschema::schema::fit::{
    MlpRecipe, encoded_network_for, fit_chain_schema, meta_for, wrapping_encoding,
};
use bodyschema::schema::train::{
    Damping, Method, MuUpdate, Prepared, SplitSizes, TrainParams, TrainState, train,
};
use bodyschema::schema::{Activation, JointEncoding, Network, Schema, SchemaKind, SchemaMap};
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
    #[arg(long, default_value_t = 1)]
    pub babble_seed: u64,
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

pub fn checkpoint_path(out: &std::path::Path) -> PathBuf {
    let mut s = out.as_os_str().to_owned();
    s.push(".ckpt");
    PathBuf::from(s)
}

pub fn run(a: Args) -> anyhow::Result<()> {
    match SchemaKind::parse(&a.kind).context("--kind")? {
        SchemaKind::Chain => run_chain(a),
        SchemaKind::Mlp => run_mlp(a),
        SchemaKind::Hybrid => run_hybrid(a),
    }
}

/// The data to learn from, what they are, and the robot's description when it is known.
fn data_of(a: &Args, default_samples: usize) -> anyhow::Result<(Dataset, String, Option<Chain>)> {
    let named = a.robot.robot.is_some() || a.robot.urdf.is_some();
    match &a.data {
        Some(path) => {
            if a.samples.is_some() {
                bail!("--samples babbles a data set; it cannot be used with --data");
            }
            let mut d = Dataset::read(path)?;
            let desc = format!("data set {} ({} samples)", path.display(), d.len());
            let description = if named {
                let chain = a.robot.chain()?;
                if !d.meta.robot.is_empty() && d.meta.robot != chain.model().name {
                    bail!(
                        "the data set was babbled on robot '{}', not '{}'",
                        d.meta.robot,
                        chain.model().name
                    );
                }
                let pts: Vec<&str> = d.meta.points.iter().map(String::as_str).collect();
                let chain = chain
                    .with_points(&pts)
                    .with_context(|| format!("the points of {}", path.display()))?;
                let joints: Vec<&str> = chain.joint_names().collect();
                if d.meta.joints != joints {
                    bail!(
                        "{}: the data's joints [{}] are not chain '{}''s [{}] (name its --chain)",
                        path.display(),
                        d.meta.joints.join(", "),
                        chain.name(),
                        joints.join(", ")
                    );
                }
                if d.meta.robot.is_empty() {
                    // A CSV without its sidecar: the command line says what body it is.
                    d.meta.robot = chain.model().name.clone();
                    d.meta.chain = chain.name().to_string();
                    d.meta.joint_units = chain
                        .joint_indices()
                        .iter()
                        .map(|&j| chain.model().joints[j].kind.unit().to_string())
                        .collect();
                }
                Some(chain)
            } else {
                match bodyschema::kinematics::builtin::load(&d.meta.robot) {
                    Ok(model) if !d.meta.chain.is_empty() => {
                        let pts: Vec<&str> = d.meta.points.iter().map(String::as_str).collect();
                        Chain::named(model, &d.meta.chain)
                            .and_then(|c| c.with_points(&pts))
                            .ok()
                    }
                    _ => None,
                }
            };
            Ok((d, desc, description))
        }
        None => {
            let mut chain = a.robot.chain()?;
            if a.robot.points.is_empty() {
                let main = chain.point_names().next().expect("a point").to_string();
                chain = chain.with_points(&[&main])?;
            }
            let samples = a.samples.unwrap_or(default_samples);
            let d = babble(
                &chain,
                &BabbleParams {
                    samples,
                    seed: a.babble_seed,
                    workspace: a.workspace.aabb()?,
                    ranges: a.ranges.ranges(&chain)?,
                    ..BabbleParams::default()
                },
            )?;
            let desc = format!(
                "{} samples babbled uniformly in the joint limits of {} / {}{}, seed {}",
                samples,
                chain.model().name,
                chain.name(),
                if a.workspace.box_mm.is_empty() {
                    String::new()
                } else {
                    format!(", kept inside the box {:?} mm", a.workspace.box_mm)
                },
                a.babble_seed
            );
            Ok((d, desc, Some(chain)))
        }
    }
}

/// Learn a kinematic-chain schema: every start in parallel rounds, the best kept.
fn run_chain(a: Args) -> anyhow::Result<()> {
    for (flag, given) in [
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
    ] {
        if given {
            bail!("{flag} is a setting of the MLP (--kind mlp); a chain schema does not take it");
        }
    }
    let t0 = Instant::now();
    let (data, desc, description) = data_of(&a, 2_000)?;
    let params = ChainFitParams {
        starts: a.starts,
        seed: a.seed,
        time_limit_s: a.time_limit_min.map(|m| m * 60.0),
        ..ChainFitParams::default()
    };
    let pb = ProgressBar::new(params.starts as u64 + u64::from(a.warm_start));
    pb.set_style(
        ProgressStyle::with_template(
            "{bar:30} start {pos}/{len} (at least {prefix}, until two agree) {msg} [{elapsed} elapsed, ~{eta} left]",
        )
        .expect("template"),
    );
    pb.set_prefix(params.min_starts.to_string());
    eprintln!(
        "learning a kinematic-chain schema of {} joints from {desc}",
        data.n_joints()
    );
    let mut best = f64::INFINITY;
    let mut progress = |r: &StartReport, k: usize| {
        best = best.min(
            r.train_rmse_mm
                .or(r.screen_rmse_mm)
                .unwrap_or(f64::INFINITY),
        );
        pb.set_position(k as u64);
        pb.set_message(format!("best {} mm", mm(best)));
        true
    };
    let (mut schema, fit) = fit_chain_schema(
        &data,
        description.as_ref(),
        a.warm_start,
        &params,
        &mut progress,
    )?;
    pb.finish_and_clear();
    let whole = score_and_record(&mut schema, description.as_ref(), &desc)?;
    schema.save(&a.out)?;
    let best_screen = fit
        .starts
        .iter()
        .filter_map(|s| s.screen_rmse_mm)
        .fold(f64::INFINITY, f64::min);
    let global = fit
        .starts
        .iter()
        .filter(|s| {
            s.screen_rmse_mm
                .is_some_and(|e| e <= best_screen * params.agreement + 1e-9)
        })
        .count();
    println!(
        "{}: kinematic-chain schema, {} numbers; train RMSE {} mm; {}; {} starts ({} at the best screened fit); {:.1} s",
        a.out.display(),
        schema.n_params(),
        mm(fit.train_rmse_mm),
        whole_line(whole.as_ref(), &data),
        fit.starts.len(),
        global,
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The schema's error against the description's kinematics over 20,000 fresh postures (when
/// there is a description), recorded in its metadata with the data and the command line.
fn score_and_record(
    schema: &mut Schema,
    description: Option<&Chain>,
    desc: &str,
) -> anyhow::Result<Option<bodyschema::schema::eval::ErrorStats>> {
    let whole = description
        .map(|chain| evaluate(schema, chain, 20_000, 1_000_003, None))
        .transpose()?;
    if let serde_json::Value::Object(t) = &mut schema.meta.training {
        t.insert("data".into(), desc.into());
        t.insert("command".into(), super::command_line().into());
        t.insert(
            "whole_range_rmse_mm".into(),
            whole.as_ref().map(|w| w.rmse_mm).into(),
        );
    }
    Ok(whole)
}

/// Learn a hybrid schema: the chain schema, then a small MLP of its residual.
fn run_hybrid(a: Args) -> anyhow::Result<()> {
    for (flag, given) in [
        ("--init", a.init.is_some()),
        ("--resume", a.resume),
        ("--split", !a.split.is_empty()),
        ("--activation", a.activation.is_some()),
        ("--encoding", a.encoding.is_some()),
        ("--method", a.method.is_some()),
        ("--recipe", a.recipe != "auto"),
    ] {
        if given {
            bail!(
                "{flag} is not a setting of the hybrid schema (its residual MLP is tanh with linear \
                 joints, trained by Adam then LM, split 80/10/10)"
            );
        }
    }
    let t0 = Instant::now();
    let (data, desc, description) = data_of(&a, 5_000)?;
    let hidden = a.hidden.clone().unwrap_or_else(|| vec![16, 16]);
    let params = TrainParams {
        method: Method::AdamLm,
        lm_epochs: a.epochs.unwrap_or(100),
        adam_epochs: a.adam_epochs,
        max_fail: a.max_fail.unwrap_or(6),
        curvature_samples: a.curvature_samples,
        time_limit_s: Some(a.time_limit_min.unwrap_or(1.0) * 60.0),
        seed: a.seed,
        ..TrainParams::default()
    };
    eprintln!(
        "learning a hybrid schema (chain + residual MLP {}) from {desc}",
        hidden
            .iter()
            .map(|h| h.to_string())
            .collect::<Vec<_>>()
            .join("-")
    );
    let mut quiet = |_: &Network, _: &TrainState| -> bodyschema::Result<bool> { Ok(true) };
    let mut schema = bodyschema::schema::fit::hybrid_schema_of(
        &data,
        description.as_ref(),
        &hidden,
        &params,
        &mut quiet,
    )?;
    let whole = score_and_record(&mut schema, description.as_ref(), &desc)?;
    schema.save(&a.out)?;
    println!(
        "{}: {}; {}; {:.1} s",
        a.out.display(),
        schema.summary(),
        match &whole {
            Some(w) => format!(
                "RMSE against the description's kinematics {} mm (max {} mm, 20,000 fresh postures)",
                mm(w.rmse_mm),
                mm(w.max_mm)
            ),
            None => "no description to test against".to_string(),
        },
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The summary line's error against the description over the data's ranges.
fn whole_line(whole: Option<&bodyschema::schema::eval::ErrorStats>, data: &Dataset) -> String {
    match whole {
        Some(w) => format!(
            "RMSE against the description's kinematics over {} {} mm (max {} mm, 20,000 fresh postures)",
            if data.meta.joint_ranges.is_some() {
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

/// Learn the paper's MLP schema.
fn run_mlp(a: Args) -> anyhow::Result<()> {
    if a.warm_start {
        bail!("--warm-start is a setting of the chain schema (--kind chain)");
    }
    let (data, chain_desc, description) = data_of(&a, 140_000)?;
    let n = data.len();
    let split = match a.split.len() {
        0 => SplitSizes {
            train: n * 5 / 7,
            val: n / 7,
            test: n / 7,
        },
        3 => SplitSizes {
            train: a.split[0],
            val: a.split[1],
            test: a.split[2],
        },
        k => bail!("--split takes train,validation,test (3 numbers), got {k}"),
    };
    let mut recipe = match a.recipe.as_str() {
        "auto" => MlpRecipe::automatic(&data),
        "paper" => MlpRecipe::paper(&data),
        r => bail!("unknown --recipe '{r}' (auto, paper)"),
    };
    if let Some(h) = &a.hidden {
        recipe.hidden = h.clone();
    }
    if let Some(act) = &a.activation {
        recipe.activations = act
            .iter()
            .map(|s| Activation::parse(s))
            .collect::<Result<Vec<_>, _>>()?;
    }
    match a.encoding.as_deref() {
        None => {}
        Some("auto") => recipe.encoding = wrapping_encoding(&data),
        Some("linear") => recipe.encoding = vec![JointEncoding::Linear; data.n_joints()],
        Some("periodic") => {
            recipe.encoding = data
                .meta
                .joint_units
                .iter()
                .map(|u| match u.as_str() {
                    "rad" => JointEncoding::Periodic,
                    _ => JointEncoding::Linear,
                })
                .collect();
            recipe
                .encoding
                .resize(data.n_joints(), JointEncoding::Periodic);
        }
        Some(e) => bail!("unknown --encoding '{e}' (auto, linear, periodic)"),
    }
    let (mut net, prepared, init_hash) = match &a.init {
        Some(path) => {
            if a.hidden.is_some() || a.activation.is_some() || a.encoding.is_some() {
                bail!(
                    "--init takes the layers, activations and input encoding from {}: leave out \
                     --hidden, --activation and --encoding",
                    path.display()
                );
            }
            let init = Schema::load(path)?;
            let want = meta_for(&data);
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
                    bail!(
                        "--init {}: the schema's {what} [{}] are not the data's [{}]",
                        path.display(),
                        has.join(", "),
                        wanted.join(", ")
                    );
                }
            }
            let net = init
                .mlp()
                .with_context(|| format!("--init {}", path.display()))?
                .clone();
            let prepared = Prepared::split_scaled(
                &data,
                split,
                a.seed,
                Some((&net.input, &net.output)),
                &net.encoding,
            )
            .with_context(|| format!("--init {}", path.display()))?;
            let hash = data_hash(net.params());
            (net, prepared, Some(hash))
        }
        None => {
            let net = encoded_network_for(
                &data,
                &recipe.hidden,
                &recipe.activations,
                &recipe.encoding,
                a.seed,
            )?;
            let prepared = Prepared::split_scaled(&data, split, a.seed, None, &recipe.encoding)?;
            (net, prepared, None)
        }
    };
    let sizes = net.sizes();
    let acts: Vec<Activation> = net.layers.iter().map(|l| l.activation).collect();
    let method = match a.method.as_deref() {
        None => recipe.params.method,
        Some("lm") => Method::Lm,
        Some("adam") => Method::Adam,
        Some("adam-lm") => Method::AdamLm,
        Some(m) => bail!("unknown --method '{m}' (lm, adam, adam-lm)"),
    };
    let damping = match a.damping.as_str() {
        "levenberg" => Damping::Levenberg,
        "marquardt" => Damping::Marquardt,
        d => bail!("unknown --damping '{d}' (levenberg, marquardt)"),
    };
    let mu_update = MuUpdate::parse(&a.mu_update).context("--mu-update")?;
    let lm_epochs = a.epochs.unwrap_or(recipe.params.lm_epochs);
    let trained = match method {
        Method::Lm => lm_epochs,
        Method::Adam => a.adam_epochs,
        Method::AdamLm => lm_epochs + a.adam_epochs,
    };
    if trained == 0 {
        bail!(
            "--epochs 0 (and --adam-epochs 0 for adam) would write an untrained schema; give at least 1"
        );
    }
    let params = TrainParams {
        mu_update,
        method,
        damping,
        lm_epochs,
        adam_epochs: a.adam_epochs,
        max_fail: a.max_fail.unwrap_or(recipe.params.max_fail),
        mu_init: a.mu_init,
        mu_dec: a.mu_dec,
        mu_inc: a.mu_inc,
        curvature_samples: a
            .curvature_samples
            .or(recipe.params.curvature_samples)
            .filter(|&c| c < split.train),
        curvature_f32: !a.curvature_f64,
        steps_per_curvature: a.steps_per_curvature,
        geodesic_acceleration: a.geodesic,
        time_limit_s: a
            .time_limit_min
            .map(|m| m * 60.0)
            .or(recipe.params.time_limit_s),
        seed: a.seed,
        ..TrainParams::default()
    };
    let id = RunIdentity {
        params: params.clone(),
        layers: sizes.clone(),
        activations: acts.iter().map(|a| a.name().to_string()).collect(),
        split,
        split_seed: a.seed,
        data_hash: data_hash(data.q.iter().chain(&data.x).copied()),
        init: init_hash.clone(),
    };
    let mut scaled = net.clone();
    scaled.input = prepared.input.clone();
    scaled.output = prepared.output.clone();
    let mut schema = Schema::mlp_schema(scaled, meta_for(&data));
    let ckpt = checkpoint_path(&a.out);
    let mut state = if a.resume {
        let (s, st) = checkpoint::load(&ckpt, &id)
            .with_context(|| format!("resuming from {}", ckpt.display()))?;
        net = s.mlp()?.clone();
        eprintln!(
            "resuming {} after {} epochs ({:.0} s)",
            ckpt.display(),
            st.history.len(),
            st.elapsed_s
        );
        st
    } else {
        TrainState::new(&net, &params)
    };

    let total = match method {
        Method::Lm => lm_epochs,
        Method::Adam => a.adam_epochs,
        Method::AdamLm => a.adam_epochs + lm_epochs,
    } as u64;
    let pb = ProgressBar::new(total);
    pb.set_style(
        ProgressStyle::with_template(
            "{bar:30} epoch {pos}/{len} {msg} [{elapsed} elapsed, ~{eta} left]",
        )
        .expect("template"),
    );
    pb.set_position(state.history.len() as u64);
    eprintln!(
        "training {:?} network {} ({} joints as sin/cos) on {} (train/val/test {}/{}/{}), {} parameters",
        method,
        sizes
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join("-"),
        net.encoding
            .iter()
            .filter(|&&e| e == JointEncoding::Periodic)
            .count(),
        chain_desc,
        split.train,
        split.val,
        split.test,
        net.n_params()
    );
    let t0 = Instant::now();
    let schema_for_ckpt = schema.clone();
    let mut observer = |_: &Network, st: &TrainState| -> bodyschema::Result<bool> {
        let r = st.history.last().expect("an epoch");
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
        pb.suspend(|| eprintln!("{line}"));
        pb.set_position(st.history.len() as u64);
        pb.set_message(format!("val {:.4} mm, mu {:.0e}", r.val_rmse_mm, r.mu));
        checkpoint::save(&ckpt, &schema_for_ckpt, st, &id)?;
        Ok(true)
    };
    if !state.finished {
        train(&mut net, &prepared, &params, &mut state, &mut observer)?;
    } else {
        net.set_params(&state.best_params);
    }
    pb.finish_and_clear();

    let best = state
        .history
        .iter()
        .rfind(|r| r.val_rmse_mm == state.best_val)
        .cloned();
    schema.map = SchemaMap::Mlp(net);
    schema.meta.training = serde_json::json!({
        "data": chain_desc,
        "data_meta": data.meta,
        "split": split,
        "split_seed": a.seed,
        "init": a.init.as_ref().map(|p| serde_json::json!({
            "schema": p.display().to_string(),
            "params_hash": init_hash,
        })),
        "params": params,
        "epochs": state.history.len(),
        "stop_reason": state.stop_reason,
        "train_seconds": state.elapsed_s,
        "best_epoch": best,
        "history": state.history,
        "command": super::command_line(),
    });
    let whole = score_and_record(&mut schema, description.as_ref(), &chain_desc)?;
    schema.save(&a.out)?;
    if !a.keep_checkpoint {
        let _ = std::fs::remove_file(&ckpt);
    }
    if let Some(b) = best {
        println!(
            "{}: best epoch {} — RMSE train {:.4} mm, validation {:.4} mm, test {:.4} mm; {}; {} epochs, {:.1} s ({}), this run {:.1} s",
            a.out.display(),
            b.epoch,
            b.train_rmse_mm,
            b.val_rmse_mm,
            b.test_rmse_mm,
            whole_line(whole.as_ref(), &data),
            state.history.len(),
            state.elapsed_s,
            state.stop_reason,
            t0.elapsed().as_secs_f64()
        );
    }
    Ok(())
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
        let named = || -> bodyschema::Result<Chain> {
            let model = bodyschema::kinematics::builtin::load(&schema.meta.robot)?;
            Chain::named(model, &schema.meta.chain)
        };
        named().with_context(|| {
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
