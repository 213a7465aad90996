//! `bodyschema report`: each report runs its experiment (`tasks::experiments`), then writes
//! the results (`report`).

use std::path::PathBuf;

use anyhow::{Context, bail};
use bodyschema::report::{self, ReportDir};
use bodyschema::schema::{Schema, shipped};
use bodyschema::tasks::experiments as exp;
use exp::act::ActReportConfig;
use exp::reach::ReachReportConfig;
use exp::schema::SchemaReportConfig;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// chain (the kinematic-chain schema on six robots: noiseless fits, global fits over 20
    /// seeds, error against noisy samples), looks (the real iCub and Panda learnt from looks
    /// chosen where the schema is least sure, beside random ones, over --draws seeds, default
    /// 20; the 95 % band's coverage; planning time), looks-recovery (the same bodies changed by a
    /// tool, a bend and a slip and followed online, looks after the change chosen against at
    /// random, --draws streams per change, default 20), real (schemas learnt from a camera's view of a
    /// perturbed iCub and Panda, reaching seen targets, following changes online), table1 (five draws, with Fig. 4), table2 (training-set sizes), table3 (reaching:
    /// Table 3, the whole joint range, timing; for the iCub also Figs. 5 and 7), align (the
    /// alignment loop, Fig. 8), obstacles (bump paths, Fig. 10), two-robots (Fig. 11; --schema:
    /// a TX90L schema of the points elbow, wrist, tcp, default the shipped one) or planner (the
    /// means of a reach chosen by imagination: arm, other arm, torso, stick), pose (pose goals:
    /// full pose and one axis, success and µs; --targets goals per row, default 1,000),
    /// pose-precision (full poses on the UR5, Panda, iiwa14 and iCub at 1 mm / 1° and
    /// 0.01 mm / 0.01°, beside TRAC-IK on one pinned core, --core; --targets goals per robot,
    /// default 300; needs `pip install pytracik`), world
    /// (the UR5, the Panda with a tool and the iCub arm in MuJoCo, feature `mujoco`: the schema
    /// learnt from the camera at 50 / 200 / 2,000 observations, reaches open and closed loop,
    /// speed; --targets goals, default 100; with each world followed through a tool, a bend and a
    /// slip, and where the wall time goes), world-recovery (those last two alone), world-looks
    /// (looks chosen where the schema is least sure against random ones, in MuJoCo; --draws
    /// seeds, default 5), world-assembly
    /// (the fuse-box assembly with contact in MuJoCo, the iCub and two TX90L; --targets trials
    /// per cell and driver, default 200).
    pub which: String,
    /// icub (the paper's 10-DoF arm + torso) or staubli-tx90l.
    #[arg(long, default_value = "icub")]
    pub robot: String,
    /// Output folder.
    #[arg(long, default_value = "reports")]
    pub out: PathBuf,
    /// Minutes per training run (default 14).
    #[arg(long)]
    pub time_limit_min: Option<f64>,
    /// Number of random draws (Table 1), seeds (looks) or streams per change (looks-recovery).
    #[arg(long)]
    pub draws: Option<usize>,
    /// looks: a marker board on each body's effector, this far (mm) along its axes: four
    /// points seen a look instead of one (the error is still judged at the effector).
    #[arg(long, value_name = "MM")]
    pub board_mm: Option<f64>,
    /// Hidden layer sizes (default: the paper's).
    #[arg(long, value_delimiter = ',')]
    pub hidden: Vec<usize>,
    /// Hidden activations, one for all layers or one per layer (e.g. sin,tanh; default the
    /// paper's tanh).
    #[arg(long, value_delimiter = ',')]
    pub activation: Vec<String>,
    /// Adam epochs before Levenberg–Marquardt (table1, table2; default 30).
    #[arg(long)]
    pub adam_epochs: Option<usize>,
    /// Samples in each epoch's JᵀJ (table1, table2; default 10,000 of the training set).
    #[arg(long)]
    pub curvature_samples: Option<usize>,
    /// How the LM damping follows each step: gain-ratio or classic (table1, table2; default
    /// as train's).
    #[arg(long)]
    pub mu_update: Option<String>,
    /// Small sizes (seconds), to check the pipeline.
    #[arg(long)]
    pub quick: bool,
    /// table3: the learnt schema to reach with (default for the iCub: the shipped one).
    #[arg(long, value_name = "FILE")]
    pub schema: Option<PathBuf>,
    /// table3: a second schema (iCub) reached with in the same run, in rows of its own.
    #[arg(long, value_name = "FILE")]
    pub compare: Option<PathBuf>,
    /// table3: targets per set (default 24,000); two-robots: pairs; planner, pose: goals.
    #[arg(long)]
    pub targets: Option<usize>,
    /// pose-precision: the core both solvers are pinned to.
    #[arg(long, default_value_t = 0)]
    pub core: usize,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.board_mm.is_some() && a.which != "looks" && a.which != "looks-recovery" {
        bail!(
            "--board-mm: only `report looks` and `report looks-recovery` take it, not `report {}`",
            a.which
        );
    }
    if let Some(mm) = a.board_mm
        && !(mm > 1.0 && mm <= 10_000.0)
    {
        bail!("--board-mm {mm}: give a lever over 1 and up to 10,000 mm");
    }
    match a.which.as_str() {
        "chain" => chain(a),
        "real" => real(a),
        "looks" => looks(a),
        "looks-recovery" => looks_recovery(a),
        "world" => world(a),
        "world-recovery" => world_recovery(a),
        "world-looks" => world_looks(a),
        "world-assembly" => world_assembly(a),
        "pose" => pose(a),
        "pose-precision" => pose_precision(a),
        "table3" => table3(a),
        "align" | "obstacles" => act(a),
        "two-robots" => two_robots(a),
        "planner" => planner(a),
        _ => schema(a),
    }
}

/// Progress lines go to stderr.
fn log(s: &str) {
    eprintln!("{s}");
}

/// The report folder `name` under `--out`.
fn dir(a: &Args, name: &str) -> anyhow::Result<ReportDir> {
    Ok(ReportDir::create(&a.out.join(name))?)
}

fn wrote(dir: &ReportDir) {
    println!("wrote {}", dir.dir.display());
}

/// `--schema FILE`, else the shipped schema `default`.
fn schema_or(a: &Args, default: &str) -> anyhow::Result<Schema> {
    Ok(match &a.schema {
        Some(f) => Schema::load(f)?,
        None => shipped::load(default)?,
    })
}

fn chain(a: Args) -> anyhow::Result<()> {
    let mut cfg = exp::chain::ChainReportConfig::default();
    if a.quick {
        cfg = cfg.quick();
    }
    let r = exp::chain::chain(&cfg, &mut log)?;
    let dir = dir(&a, "chain-schema")?;
    report::chain_tables::write_chain(&cfg, &r, &dir, &super::command_line())?;
    wrote(&dir);
    Ok(())
}

fn real(a: Args) -> anyhow::Result<()> {
    let mut cfg = exp::real_body::RealReportConfig::default();
    if a.quick {
        cfg = cfg.quick();
    }
    let dir = dir(&a, "real-body")?;
    let r = exp::real_body::real_body(&cfg, &mut log)?;
    report::real_body_tables::write_real_body(&cfg, &r, &dir, &super::command_line())?;
    wrote(&dir);
    Ok(())
}

/// The looks reports' folder: looks/, or looks-board/ seen through a marker board.
fn looks_dir(a: &Args) -> anyhow::Result<ReportDir> {
    dir(
        a,
        if a.board_mm.is_some() {
            "looks-board"
        } else {
            "looks"
        },
    )
}

fn looks(a: Args) -> anyhow::Result<()> {
    let mut cfg = exp::looks::LooksConfig::default();
    if a.quick {
        cfg = cfg.quick();
    }
    if let Some(d) = a.draws {
        if !(1..=1000).contains(&d) {
            bail!("--draws {d}: give 1 to 1000 seeds");
        }
        cfg.seeds = d as u64;
    }
    cfg.board_mm = a.board_mm;
    let dir = looks_dir(&a)?;
    let r = exp::looks::looks(&cfg, &mut log)?;
    report::looks_tables::write_looks(&cfg, &r, &dir, &super::command_line())?;
    wrote(&dir);
    Ok(())
}

/// Recovery after a change, looks chosen against at random (looks/looks_recovery.md).
fn looks_recovery(a: Args) -> anyhow::Result<()> {
    let mut cfg = exp::recovery_looks::RecoveryLooksConfig::default();
    if a.quick {
        cfg = cfg.quick();
    }
    if let Some(d) = a.draws {
        if !(1..=1000).contains(&d) {
            bail!("--draws {d}: give 1 to 1000 streams");
        }
        cfg.streams = d as u64;
    }
    cfg.board_mm = a.board_mm;
    let dir = looks_dir(&a)?;
    let r = exp::recovery_looks::recovery_looks(&cfg, &mut log)?;
    report::looks_recovery_tables::write_looks_recovery(&cfg, &r, &dir, &super::command_line())?;
    wrote(&dir);
    Ok(())
}

fn pose_precision(a: Args) -> anyhow::Result<()> {
    let mut cfg = exp::pose_precision::PrecisionConfig {
        core: a.core,
        ..Default::default()
    };
    if a.quick {
        cfg = cfg.quick();
    }
    if let Some(n) = a.targets {
        if !(1..=100_000).contains(&n) {
            bail!("--targets {n}: give 1 to 100000 pose goals per robot");
        }
        cfg.goals = n;
    }
    let dir = dir(&a, "pose-precision")?;
    let r = exp::pose_precision::pose_precision(&cfg, &mut log)?;
    report::pose_precision_tables::write_pose_precision(&r, &dir, &super::command_line())?;
    wrote(&dir);
    Ok(())
}

fn pose(a: Args) -> anyhow::Result<()> {
    let n = a.targets.unwrap_or(if a.quick { 50 } else { 1000 });
    if n == 0 || n > 1_000_000 {
        bail!("--targets {n}: give 1 to 1000000 pose goals per row");
    }
    let dir = dir(&a, "pose")?;
    let rows = exp::pose::pose(n)?;
    let threads = rayon::current_num_threads();
    report::pose_tables::write_pose(&rows, threads, &dir, &super::command_line())?;
    for r in &rows {
        eprintln!(
            "{} / {}: {:.1} % within 1 mm and 1°, median {:.0} µs",
            r.body,
            r.goal,
            100.0 * r.success,
            r.median_us
        );
    }
    wrote(&dir);
    Ok(())
}

/// The schema report's configuration from the flags, checked before any work.
fn schema_config(a: &Args) -> anyhow::Result<SchemaReportConfig> {
    let mut cfg = match a.robot.as_str() {
        "icub" => SchemaReportConfig::icub(),
        "staubli-tx90l" => SchemaReportConfig::tx90l(),
        r => bail!("no schema report for robot '{r}' (icub, staubli-tx90l)"),
    };
    if a.quick {
        cfg = cfg.quick();
    }
    if let Some(m) = a.time_limit_min {
        cfg.params.time_limit_s = Some(m * 60.0);
    }
    if let Some(d) = a.draws {
        cfg.draws = d;
    }
    if !a.hidden.is_empty() {
        cfg.hidden = a.hidden.clone();
    }
    if !a.activation.is_empty() {
        cfg.activations = a
            .activation
            .iter()
            .map(|s| bodyschema::schema::Activation::parse(s))
            .collect::<Result<_, _>>()?;
    }
    // Checked here, not after babbling the pool.
    bodyschema::schema::fit::hidden_activations(cfg.hidden.len(), &cfg.activations)
        .context("--activation")?;
    if let Some(n) = a.adam_epochs {
        cfg.params.adam_epochs = n;
    }
    if let Some(n) = a.curvature_samples {
        // 0 is refused by the trainer, with the same message as for `train`.
        cfg.params.curvature_samples = Some(n);
    }
    if let Some(u) = &a.mu_update {
        cfg.params.mu_update =
            bodyschema::schema::train::MuUpdate::parse(u).context("--mu-update")?;
    }
    Ok(cfg)
}

fn schema(a: Args) -> anyhow::Result<()> {
    let cfg = schema_config(&a)?;
    if !matches!(a.which.as_str(), "table1" | "table2") {
        bail!(
            "unknown report '{}' (chain, real, table1, table2, table3, align, obstacles, two-robots, planner)",
            a.which
        );
    }
    let dir = dir(&a, &format!("schema-{}", a.robot))?;
    let command = super::command_line();
    if a.which == "table1" {
        let t = exp::schema::table1(&cfg, &mut log)?;
        report::schema_tables::write_table1(&cfg, &t, &dir, &command)?;
    } else {
        let t = exp::schema::table2(&cfg, &mut log)?;
        report::schema_tables::write_table2(&cfg, &t, &dir, &command)?;
    }
    wrote(&dir);
    Ok(())
}

fn table3(a: Args) -> anyhow::Result<()> {
    let mut cfg = match a.robot.as_str() {
        "icub" => ReachReportConfig::icub(),
        "staubli-tx90l" => ReachReportConfig::tx90l(),
        r => bail!("no reaching report for robot '{r}' (icub, staubli-tx90l)"),
    };
    if a.quick {
        cfg = cfg.quick();
    }
    if let Some(n) = a.targets {
        cfg.targets = n;
    }
    let schema = match (&a.schema, a.robot.as_str()) {
        (Some(f), _) => Schema::load(f)?,
        (None, "icub") => shipped::load(shipped::ICUB_MLP)?,
        (None, r) => bail!(
            "table3 for '{r}' needs --schema FILE (e.g. reports/schema-{r}/best.safetensors from \
             `bodyschema report table1 --robot {r}`)"
        ),
    };
    let dir = dir(&a, &format!("reach-{}", a.robot))?;
    let compare = a.compare.as_deref().map(Schema::load).transpose()?;
    let t = exp::reach::table3(&cfg, &schema, compare.as_ref(), &mut log)?;
    report::reach_tables::write_table3(&cfg, &schema, &t, &dir, &super::command_line())?;
    wrote(&dir);
    Ok(())
}

fn act(a: Args) -> anyhow::Result<()> {
    if a.robot != "icub" {
        bail!("the {} report runs on the iCub (--robot icub)", a.which);
    }
    let mut cfg = ActReportConfig::icub();
    if a.quick {
        cfg = cfg.quick();
    }
    let schema = schema_or(&a, shipped::ICUB_MLP)?;
    let dir = dir(&a, "act-icub")?;
    let command = super::command_line();
    if a.which == "align" {
        alignment(&cfg, &schema, &dir, &command, &mut log)?;
    } else {
        avoidance(&cfg, &schema, &dir, &command, &mut log)?;
    }
    wrote(&dir);
    Ok(())
}

/// The alignment experiment and its report (also the demo's).
pub fn alignment(
    cfg: &ActReportConfig,
    schema: &Schema,
    dir: &ReportDir,
    command: &str,
    log: exp::Progress,
) -> anyhow::Result<Vec<exp::act::AlignRow>> {
    let r = exp::act::alignment(cfg, schema, log)?;
    report::act_tables::write_alignment(cfg, &r, dir, command)?;
    Ok(r.rows)
}

/// The obstacle experiment and its report (also the demo's).
pub fn avoidance(
    cfg: &ActReportConfig,
    schema: &Schema,
    dir: &ReportDir,
    command: &str,
    log: exp::Progress,
) -> anyhow::Result<exp::act::AvoidSummary> {
    let r = exp::act::avoidance(cfg, schema, log)?;
    report::act_tables::write_avoidance(cfg, &r, dir, command)?;
    Ok(r.summary)
}

/// The kinematic assembly over `trials` layouts and its report: assembly.{md,csv} and the
/// first trial's paths (`task` and the demo run it).
pub fn assembly(
    scene: &bodyschema::tasks::scene::Scene,
    cell: &bodyschema::tasks::assembly::Workcell,
    trials: usize,
    seed: u64,
    dir: &ReportDir,
    command: &str,
    done: &(dyn Fn() + Sync),
) -> anyhow::Result<exp::assembly::AssemblySummary> {
    let mut csv = report::assembly_tables::AssemblyCsv::create(dir)?;
    let run = exp::assembly::assembly(scene, cell, trials, seed, &mut |t| csv.add(t), done)?;
    csv.commit()?;
    report::assembly_tables::write_assembly(scene, cell, &run, dir, command)?;
    Ok(run.summary)
}

/// The assembly's success against perception noise and its report (assembly-noise.*).
pub fn assembly_noise_curve(
    scene: &bodyschema::tasks::scene::Scene,
    cell: &bodyschema::tasks::assembly::Workcell,
    noise_mm: &[f64],
    trials: usize,
    seed: u64,
    dir: &ReportDir,
    command: &str,
) -> anyhow::Result<Vec<exp::assembly::NoiseRow>> {
    let rows = exp::assembly::assembly_noise_curve(scene, cell, noise_mm, trials, seed)?;
    report::assembly_tables::write_noise_curve(scene, cell, trials, &rows, dir, command)?;
    Ok(rows)
}

fn planner(a: Args) -> anyhow::Result<()> {
    if a.robot != "icub" {
        bail!("the planner report runs on the iCub (--robot icub)");
    }
    let schema = schema_or(&a, shipped::ICUB)?;
    let dir = dir(&a, "planner-icub")?;
    let goals = a.targets.unwrap_or(if a.quick { 100 } else { 1000 });
    let p = exp::act::planner(&schema, goals, 1)?;
    report::act_tables::write_planner(&p, &dir, &super::command_line())?;
    for (r, _) in &p.rows {
        eprintln!(
            "planner, {}: {} goals: {}; true RMSE {:.2} mm, {} chosen but > 5 mm off",
            r.knowledge,
            r.goals,
            report::act_tables::counts(&r.chosen),
            r.rmse_mm,
            r.false_accepts
        );
    }
    wrote(&dir);
    Ok(())
}

fn two_robots(a: Args) -> anyhow::Result<()> {
    // A TX90L schema of the points elbow, wrist, tcp; default: the shipped one.
    let schema = schema_or(&a, shipped::TX90L_LINKS)?;
    let dir = dir(&a, "two-robots")?;
    let pairs = a.targets.unwrap_or(if a.quick { 100 } else { 1000 });
    let r = exp::two_robots::two_robots(&schema, pairs, 5, &mut log)?;
    report::act_tables::write_two_robots(&r, &dir, &super::command_line())?;
    wrote(&dir);
    Ok(())
}

fn world(a: Args) -> anyhow::Result<()> {
    let r = exp::world::world(a.quick, a.targets, &mut log)?;
    let dir = dir(&a, "world")?;
    let engine = exp::world::ENGINE;
    report::world_tables::write_world(&r, engine, &dir, &super::command_line())?;
    wrote(&dir);
    Ok(())
}

/// The change recovery and speed of `report world` alone (world_recovery.md).
fn world_recovery(a: Args) -> anyhow::Result<()> {
    let r = exp::world::world_recovery(a.quick, &mut log)?;
    let dir = dir(&a, "world")?;
    let engine = exp::world::ENGINE;
    report::world_tables::write_world_recovery(&r, engine, &dir, &super::command_line())?;
    wrote(&dir);
    Ok(())
}

/// Looks chosen against random ones in MuJoCo (world_looks.md).
fn world_looks(a: Args) -> anyhow::Result<()> {
    use exp::world_looks::WorldLooksConfig;
    let mut cfg = WorldLooksConfig::default();
    if a.quick {
        cfg = cfg.quick();
    }
    if let Some(d) = a.draws {
        anyhow::ensure!((1..=1000).contains(&d), "--draws {d}: give 1 to 1000 seeds");
        cfg.seeds = d as u64;
    }
    let r = exp::world_looks::world_looks(&cfg, &mut log)?;
    let dir = dir(&a, "world")?;
    let engine = exp::world::ENGINE;
    report::world_looks_tables::write_world_looks(&cfg, &r, engine, &dir, &super::command_line())?;
    println!("wrote {}", dir.dir.join("world_looks.md").display());
    Ok(())
}

/// The fuse-box assembly with contact in MuJoCo and in the computed world (world_assembly.md).
fn world_assembly(a: Args) -> anyhow::Result<()> {
    let r = exp::world::world_assembly(a.quick, a.targets, &mut log)?;
    let dir = dir(&a, "world")?;
    report::world_tables::write_world_assembly(&r, &dir, &super::command_line())?;
    println!("wrote {}", dir.dir.join("world_assembly.md").display());
    Ok(())
}
