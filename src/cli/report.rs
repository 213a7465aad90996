use std::path::PathBuf;

use anyhow::{Context, bail};
use bodyschema::report::ReportDir;
use bodyschema::report::reach_tables::{self, ReachReportConfig};
use bodyschema::report::schema_tables::{self, SchemaReportConfig};
use bodyschema::schema::{Schema, shipped};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// chain (the kinematic-chain schema on six robots: noiseless fits, global fits over 20
    /// seeds, error against noisy samples), real (schemas learnt from a camera's view of a
    /// perturbed iCub and Panda, reaching seen targets, following changes online), table1 (five draws, with Fig. 4), table2 (training-set sizes), table3 (reaching:
    /// Table 3, the whole joint range, timing; for the iCub also Figs. 5 and 7), align (the
    /// alignment loop, Fig. 8), obstacles (bump paths, Fig. 10), two-robots (Fig. 11; --schema:
    /// a TX90L schema of the points elbow, wrist, tcp, default the shipped one) or planner (the
    /// means of a reach chosen by imagination: arm, other arm, torso, stick), pose (pose goals:
    /// full pose and one axis, success and µs; --targets goals per row, default 1,000), world
    /// (the UR5, the Panda with a tool and the iCub arm in MuJoCo, feature `mujoco`: the schema
    /// learnt from the camera at 50 / 200 / 2,000 observations, reaches open and closed loop,
    /// speed; --targets goals, default 100; with each world followed through a tool, a bend and a
    /// slip, and where the wall time goes), world-recovery (those last two alone), world-assembly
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
    /// Number of random draws (Table 1).
    #[arg(long)]
    pub draws: Option<usize>,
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
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.which == "chain" {
        return chain(a);
    }
    if a.which == "real" {
        use bodyschema::report::real_body_tables::{RealReportConfig, real_report};
        let mut cfg = RealReportConfig::default();
        if a.quick {
            cfg = cfg.quick();
        }
        let dir = ReportDir::create(&a.out.join("real-body"))?;
        let mut log = |s: &str| eprintln!("{s}");
        real_report(&cfg, &dir, &super::command_line(), &mut log)?;
        println!("wrote {}", dir.dir.display());
        return Ok(());
    }
    if a.which == "world" {
        return world(a);
    }
    if a.which == "world-recovery" {
        return world_recovery(a);
    }
    if a.which == "world-assembly" {
        return world_assembly(a);
    }
    if a.which == "pose" {
        let n = a.targets.unwrap_or(if a.quick { 50 } else { 1000 });
        if n == 0 || n > 1_000_000 {
            bail!("--targets {n}: give 1 to 1000000 pose goals per row");
        }
        let dir = ReportDir::create(&a.out.join("pose"))?;
        let rows = bodyschema::report::pose_tables::pose_report(n, &dir, &super::command_line())?;
        for r in &rows {
            eprintln!(
                "{} / {}: {:.1} % within 1 mm and 1°, median {:.0} µs",
                r.body,
                r.goal,
                100.0 * r.success,
                r.median_us
            );
        }
        println!("wrote {}", dir.dir.display());
        return Ok(());
    }
    if a.which == "table3" {
        return table3(a);
    }
    if a.which == "align" || a.which == "obstacles" {
        return act(a);
    }
    if a.which == "two-robots" {
        return two_robots(a);
    }
    if a.which == "planner" {
        return planner(a);
    }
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
    let dir = ReportDir::create(&a.out.join(format!("schema-{}", a.robot)))?;
    let command = super::command_line();
    let mut log = |s: &str| eprintln!("{s}");
    match a.which.as_str() {
        "table1" => {
            schema_tables::table1(&cfg, &dir, &command, &mut log)?;
        }
        "table2" => {
            schema_tables::table2(&cfg, &dir, &command, &mut log)?;
        }
        w => bail!(
            "unknown report '{w}' (chain, real, table1, table2, table3, align, obstacles, two-robots, planner)"
        ),
    }
    println!("wrote {}", dir.dir.display());
    Ok(())
}

fn chain(a: Args) -> anyhow::Result<()> {
    use bodyschema::report::chain_tables::{ChainReportConfig, chain_report};
    let mut cfg = ChainReportConfig::default();
    if a.quick {
        cfg = cfg.quick();
    }
    let dir = ReportDir::create(&a.out.join("chain-schema"))?;
    let mut log = |s: &str| eprintln!("{s}");
    chain_report(&cfg, &dir, &super::command_line(), &mut log)?;
    println!("wrote {}", dir.dir.display());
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
    let dir = ReportDir::create(&a.out.join(format!("reach-{}", a.robot)))?;
    let command = super::command_line();
    let mut log = |s: &str| eprintln!("{s}");
    let compare = a.compare.as_deref().map(Schema::load).transpose()?;
    reach_tables::reach_report(&cfg, &schema, compare.as_ref(), &dir, &command, &mut log)?;
    println!("wrote {}", dir.dir.display());
    Ok(())
}

fn act(a: Args) -> anyhow::Result<()> {
    use bodyschema::report::act_tables::{self, ActReportConfig};
    if a.robot != "icub" {
        bail!("the {} report runs on the iCub (--robot icub)", a.which);
    }
    let mut cfg = ActReportConfig::icub();
    if a.quick {
        cfg = cfg.quick();
    }
    let schema = match &a.schema {
        Some(f) => Schema::load(f)?,
        None => shipped::load(shipped::ICUB_MLP)?,
    };
    let dir = ReportDir::create(&a.out.join("act-icub"))?;
    let command = super::command_line();
    let mut log = |s: &str| eprintln!("{s}");
    if a.which == "align" {
        act_tables::align_report(&cfg, &schema, &dir, &command, &mut log)?;
    } else {
        act_tables::avoid_report(&cfg, &schema, &dir, &command, &mut log)?;
    }
    println!("wrote {}", dir.dir.display());
    Ok(())
}

fn planner(a: Args) -> anyhow::Result<()> {
    use bodyschema::report::act_tables;
    if a.robot != "icub" {
        bail!("the planner report runs on the iCub (--robot icub)");
    }
    let schema = match &a.schema {
        Some(f) => Schema::load(f)?,
        None => shipped::load(shipped::ICUB)?,
    };
    let dir = ReportDir::create(&a.out.join("planner-icub"))?;
    let goals = a.targets.unwrap_or(if a.quick { 100 } else { 1000 });
    let rows = act_tables::planner_report(&schema, goals, 1, &dir, &super::command_line())?;
    for r in rows {
        eprintln!(
            "planner, {}: {} goals: {}; true RMSE {:.2} mm, {} chosen but > 5 mm off",
            r.knowledge,
            r.goals,
            r.chosen
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", "),
            r.rmse_mm,
            r.false_accepts
        );
    }
    println!("wrote {}", dir.dir.display());
    Ok(())
}

fn two_robots(a: Args) -> anyhow::Result<()> {
    use bodyschema::report::act_tables;
    // A TX90L schema of the points elbow, wrist, tcp; default: the shipped one.
    let schema = match &a.schema {
        Some(f) => Schema::load(f)?,
        None => shipped::load(shipped::TX90L_LINKS)?,
    };
    let dir = ReportDir::create(&a.out.join("two-robots"))?;
    let mut log = |s: &str| eprintln!("{s}");
    let pairs = a.targets.unwrap_or(if a.quick { 100 } else { 1000 });
    act_tables::two_robots_report(&schema, pairs, 5, &dir, &super::command_line(), &mut log)?;
    println!("wrote {}", dir.dir.display());
    Ok(())
}

const WORLDS: [(&str, &str); 3] = [
    ("UR5", "examples/worlds/ur5.toml"),
    ("Panda with a tool", "examples/worlds/panda-tool.toml"),
    ("iCub arm and torso", "examples/worlds/icub-arm-torso.toml"),
];

fn world(a: Args) -> anyhow::Result<()> {
    use bodyschema::report::world_tables::{WorldEntry, WorldExtra, world_report_with};
    use bodyschema::tasks::world_run::{WorldRunParams, figures};
    use bodyschema::world::file::WorldSetup;
    let counts: &[usize] = if a.quick {
        &[50, 100]
    } else {
        &[50, 200, 2000]
    };
    let params = WorldRunParams {
        looks: if a.quick { 100 } else { 200 },
        check_looks: if a.quick { 30 } else { 100 },
        goals: a.targets.unwrap_or(if a.quick { 10 } else { 100 }),
        ..WorldRunParams::default()
    };
    let mut got = Vec::new();
    for (name, file) in WORLDS {
        let setup = WorldSetup::load(std::path::Path::new(file))?;
        let mut w = report_world(&setup)?;
        let f = figures(
            w.as_mut(),
            &setup.body.nominal,
            counts,
            &params,
            &mut |stage, i, n| {
                if i % 100 == 0 {
                    eprintln!("{name}: {stage} {i}/{n}");
                }
                true
            },
        )
        .with_context(|| format!("world {file}"))?;
        let extra = world_extras(name, &setup, a.quick).with_context(|| format!("world {file}"))?;
        got.push((name, file, f, extra));
    }
    let entries: Vec<WorldEntry> = got
        .iter()
        .map(|(name, file, f, _)| WorldEntry {
            name,
            file,
            figures: f,
        })
        .collect();
    let extras: Vec<WorldExtra> = got
        .iter()
        .map(|(name, _, _, (recovery, speed, frame_ms))| WorldExtra {
            name,
            recovery,
            speed,
            frame_ms: *frame_ms,
        })
        .collect();
    let dir = ReportDir::create(&a.out.join("world"))?;
    world_report_with(
        &entries,
        &extras,
        "MuJoCo 3.17",
        &dir,
        &super::command_line(),
    )?;
    println!("wrote {}", dir.dir.display());
    Ok(())
}

#[cfg(feature = "mujoco")]
fn report_world(
    setup: &bodyschema::world::file::WorldSetup,
) -> anyhow::Result<Box<dyn bodyschema::world::JudgedWorld>> {
    Ok(Box::new(setup.mujoco()?))
}

#[cfg(not(feature = "mujoco"))]
fn report_world(
    setup: &bodyschema::world::file::WorldSetup,
) -> anyhow::Result<Box<dyn bodyschema::world::JudgedWorld>> {
    bail!(
        "{}: report world runs in MuJoCo; build with `scripts/mujoco-lib.sh && cargo build \
         --release --features mujoco`",
        setup.file.display()
    )
}

/// The assembly cells in MuJoCo: the world file of the inserting arm, the scene, the paper's
/// overall success on its real cell (%).
#[cfg(feature = "mujoco")]
const CELLS: [(&str, &str, &str, f64); 2] = [
    (
        "iCub",
        "examples/worlds/icub-arm-torso.toml",
        "icub-fuse-box",
        60.0,
    ),
    (
        "two TX90L",
        "examples/worlds/tx90l-cell.toml",
        "staubli-fuse-box",
        95.0,
    ),
];

/// The fuse-box assembly with contact in MuJoCo and in the computed world (world_assembly.md).
#[cfg(feature = "mujoco")]
fn world_assembly(a: Args) -> anyhow::Result<()> {
    use bodyschema::report::world_tables::{AssemblyEntry, assembly_report};
    use bodyschema::tasks::assembly::cells::cell_figures;
    use bodyschema::tasks::assembly::physical::PhysicalParams;
    use bodyschema::tasks::scene::Scene;
    use bodyschema::world::file::Engine;
    use bodyschema::world::file::WorldSetup;
    let trials = a.targets.unwrap_or(if a.quick { 10 } else { 200 });
    let looks = if a.quick { 100 } else { 500 };
    let mut got = Vec::new();
    for (name, file, scene, paper) in CELLS {
        let setup = WorldSetup::load(std::path::Path::new(file))?;
        let scene = Scene::builtin(scene)?;
        for (world, engine) in [("MuJoCo", Engine::Mujoco), ("computed", Engine::Kinematic)] {
            let mut last = std::time::Instant::now();
            let figures = cell_figures(
                &setup,
                &scene,
                engine,
                looks,
                trials,
                1,
                &PhysicalParams::default(),
                &mut |stage, i, n| {
                    if last.elapsed().as_secs_f64() > 10.0 {
                        eprintln!("{name} in {world}: {stage} {i}/{n}");
                        last = std::time::Instant::now();
                    }
                    true
                },
            )
            .with_context(|| format!("cell {name} ({file}) in {world}"))?;
            got.push((
                name,
                world,
                format!("{file}, {}", scene.name),
                paper,
                figures,
            ));
        }
    }
    let entries: Vec<AssemblyEntry> = got
        .iter()
        .map(|(name, world, files, paper, figures)| AssemblyEntry {
            name,
            world,
            files,
            paper_pct: *paper,
            figures,
        })
        .collect();
    let dir = ReportDir::create(&a.out.join("world"))?;
    assembly_report(&entries, &dir, &super::command_line())?;
    println!("wrote {}", dir.dir.join("world_assembly.md").display());
    Ok(())
}

#[cfg(not(feature = "mujoco"))]
fn world_assembly(_: Args) -> anyhow::Result<()> {
    bail!(
        "report world-assembly runs in MuJoCo; build with `scripts/mujoco-lib.sh && cargo build \
         --release --features mujoco`"
    )
}

/// The change recovery and speed of `report world` alone (world_recovery.md).
fn world_recovery(a: Args) -> anyhow::Result<()> {
    use bodyschema::report::world_tables::{WorldExtra, recovery_report};
    use bodyschema::world::file::WorldSetup;
    let mut got = Vec::new();
    for (name, file) in WORLDS {
        let setup = WorldSetup::load(std::path::Path::new(file))?;
        let extra = world_extras(name, &setup, a.quick).with_context(|| format!("world {file}"))?;
        got.push((name, extra));
    }
    let extras: Vec<WorldExtra> = got
        .iter()
        .map(|(name, (recovery, speed, frame_ms))| WorldExtra {
            name,
            recovery,
            speed,
            frame_ms: *frame_ms,
        })
        .collect();
    let dir = ReportDir::create(&a.out.join("world"))?;
    recovery_report(&extras, "MuJoCo 3.17", &dir, &super::command_line())?;
    println!("wrote {}", dir.dir.display());
    Ok(())
}

/// The changes each report world is followed through (chain joints 0-based). The UR5 carries
/// two markers, and a grasp moves every point, so it gets no tool.
#[cfg(feature = "mujoco")]
fn world_changes(
    name: &str,
) -> Vec<(
    &'static str,
    Option<bodyschema::tasks::on_real_body::Change>,
)> {
    use bodyschema::tasks::on_real_body::Change;
    let mut v = vec![("no change", None)];
    v.extend(match name {
        "UR5" => vec![
            (
                "the forearm bent 3°",
                Some(Change::Bend {
                    joint: 3,
                    axis: [0.0, 1.0, 0.0],
                    deg: 3.0,
                }),
            ),
            (
                "the elbow encoder slipped 2°",
                Some(Change::Slip { joint: 2, deg: 2.0 }),
            ),
        ],
        "Panda with a tool" => vec![
            ("the tool slid 50 mm", Some(Change::Grasp([0.0, 0.0, 50.0]))),
            (
                "the forearm bent 3°",
                Some(Change::Bend {
                    joint: 4,
                    axis: [1.0, 0.0, 0.0],
                    deg: 3.0,
                }),
            ),
            (
                "the elbow encoder slipped 2°",
                Some(Change::Slip { joint: 3, deg: 2.0 }),
            ),
        ],
        _ => vec![
            (
                "a 150 mm tool grasped",
                Some(Change::Grasp([0.0, 0.0, 150.0])),
            ),
            (
                "the forearm bent 3°",
                Some(Change::Bend {
                    joint: 7,
                    axis: [0.0, 1.0, 0.0],
                    deg: 3.0,
                }),
            ),
            (
                "the elbow encoder slipped 2°",
                Some(Change::Slip { joint: 6, deg: 2.0 }),
            ),
        ],
    });
    v
}

type Extras = (
    bodyschema::tasks::world_run::Recovery,
    bodyschema::tasks::world_run::WorldSpeed,
    Option<[f64; 3]>,
);

/// A report world's change recovery, speed and frame cost, in MuJoCo.
#[cfg(feature = "mujoco")]
fn world_extras(
    name: &str,
    setup: &bodyschema::world::file::WorldSetup,
    quick: bool,
) -> anyhow::Result<Extras> {
    use bodyschema::tasks::world_run::{RecoveryParams, recovery, speed};
    let changes = world_changes(name);
    let names: Vec<&str> = changes.iter().map(|c| c.0).collect();
    let params = if quick {
        RecoveryParams {
            learn_looks: 120,
            check_looks: 20,
            after_looks: 40,
            streams: 2,
            ..RecoveryParams::default()
        }
    } else {
        RecoveryParams::default()
    };
    let mut w = setup.mujoco()?;
    let r = recovery(
        &mut w,
        &setup.body.nominal,
        &names,
        &mut |w, k| {
            let mut s = setup.clone();
            if let Some(c) = &changes[k].1 {
                c.apply(&mut s.body)?;
            }
            s.carry_change(w)
        },
        &params,
        &mut |stage, i, n| {
            if i % 100 == 0 {
                eprintln!("{name}: recovery, {stage} {i}/{n}");
            }
            true
        },
    )?;
    // The speed on the body as it was learnt.
    setup.carry_change(&mut w)?;
    let (looks, reaches, frames) = if quick { (30, 3, 5) } else { (200, 20, 30) };
    let sp = speed(
        &mut w,
        &setup.body.nominal,
        looks,
        reaches,
        10.0,
        params.seed,
        &params.settle,
    )?;
    let (multi, find) = w.frame_cost(4, frames)?;
    let (single, _) = w.frame_cost(0, frames)?;
    eprintln!(
        "{name}: recovery {:.0} s wall; frame {multi:.1} ms 4× multisampled, {single:.1} ms not; reaching at {:.2}× real time",
        r.wall_seconds,
        sp.follow_sim_s / sp.follow_wall_s.max(1e-9)
    );
    Ok((r, sp, Some([multi, single, find])))
}

#[cfg(not(feature = "mujoco"))]
fn world_extras(
    _name: &str,
    setup: &bodyschema::world::file::WorldSetup,
    _quick: bool,
) -> anyhow::Result<Extras> {
    bail!(
        "{}: report world runs in MuJoCo; build with `--features mujoco`",
        setup.file.display()
    )
}
