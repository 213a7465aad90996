//! `bodyschema reach`: relax the body to one target or to every target of a CSV file. A thin
//! edge over [`bodyschema::body::Body`]: it parses the flags and targets into a body's spec and
//! goals, and prints.
//!
//! - `pose`: pose goals (`--orientation`, a targets file of poses);
//! - `plan`: `--plan`, the iCub's means imagined;
//! - `task`: `--task FILE`, a PMP task file;
//! - `table`: what it prints.

mod plan;
mod pose;
mod table;
mod task;

use std::path::PathBuf;

use anyhow::{Context, bail};
use bodyschema::body::{
    Approach, Arms, ArmsSpec, Body, MAX_TARGET_MM, PointGoals, PointsReach, Tuning,
};
use bodyschema::report::reach_tables;
use bodyschema::schema::Schema;

use super::robot::{BodyArgs, MeshArgs};
use table::{parse_tool, print_single, results_csv};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The body (default the iCub; for the iCub, --arm picks the chains) and how it knows
    /// itself.
    #[command(flatten)]
    pub body: BodyArgs,
    /// iCub: right, left or both (two goals, the torso shared).
    #[arg(long, default_value = "right")]
    pub arm: String,
    /// iCub: freeze the torso (the arm alone reaches).
    #[arg(long)]
    pub no_torso: bool,
    /// One target (mm, root frame): x,y,z. With --arm both, the right hand's.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub target: Vec<f64>,
    /// With --arm both: the left hand's target (mm).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub target_left: Vec<f64>,
    /// A CSV file of targets, one row each, with a header: x,y,z, or <point>_x,<point>_y,
    /// <point>_z for every goal point (two hands: r_palm_x,...,l_palm_z).
    #[arg(long, value_name = "FILE", conflicts_with = "target")]
    pub targets: Option<PathBuf>,
    /// A task file (TOML, format bodyschema-task/1): the network, goals and timing (see
    /// examples/tasks/). Replaces the robot, body and target options.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["target", "targets", "schema", "exact"])]
    pub task: Option<PathBuf>,
    /// Hand approach: a second attractor on the wrist, above the palm target ("above") or beside
    /// it ("side"). Needs the wrist point (exact body, or a schema learnt with it).
    #[arg(long, value_name = "above|side")]
    pub approach: Option<String>,
    /// Reach with a tool tip: "stick" (held in both hands; needs --arm both) or "rod" (right hand;
    /// needs the wrist point), with an optional length in mm ("stick:250"). The tool map is
    /// learnt on the fly (babbling with the tool, one hidden layer of logistic units) unless
    /// --tool-schema gives it.
    #[arg(long, value_name = "stick|rod[:MM]")]
    pub tool: Option<String>,
    /// iCub: imagine first and choose the means — the right arm, the left arm, each with the
    /// torso recruited, then a stick of this length past the right palm (mm; 0: no stick) — and
    /// say which reaches --target, and where the chosen one truly ends. Nothing else runs.
    /// Refuses --trajectory, --plot and --view, which it does not write.
    #[arg(long, value_name = "STICK_MM", num_args = 0..=1, default_missing_value = "200", conflicts_with_all = ["trajectory", "plot", "view"])]
    pub plan: Option<f64>,
    /// A learnt tool map (safetensors) to use with --tool.
    #[arg(long, value_name = "FILE", requires = "tool")]
    pub tool_schema: Option<PathBuf>,
    /// Save the tool map learnt on the fly.
    #[arg(long, value_name = "FILE", requires = "tool")]
    pub save_tool: Option<PathBuf>,
    /// Duration of the motion (s).
    #[arg(long, default_value_t = 1.0)]
    pub tau: f64,
    /// Integration steps over the motion.
    #[arg(long, default_value_t = 4)]
    pub steps: usize,
    /// Imagined restarts (random start postures, seeded) tried while a goal is not reached.
    #[arg(long, default_value_t = 10)]
    pub restarts: usize,
    /// A pose goal: the hand's orientation at --target, as q:W,X,Y,Z (a unit quaternion),
    /// aa:X,Y,Z:DEG (axis and angle) or AXIS:X,Y,Z (one hand axis pointing along X,Y,Z, e.g.
    /// z:0,0,-1 for pointing down). Needs --exact or a schema learnt with the hand's markers.
    #[arg(long, value_name = "ORIENTATION", requires = "target", conflicts_with_all = ["tool", "approach", "task", "targets", "plan", "trajectory", "plot", "view", "target_left", "points"])]
    pub orientation: Option<String>,
    /// Start posture (deg, one value per joint); default: the robot's start posture.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub start: Vec<f64>,
    /// Reached when the body model's residual is at most this (mm; default 1). For a pose goal:
    /// the hand's position within this (default 0.01 mm, TRAC-IK's 1e-5 m).
    #[arg(long)]
    pub tolerance_mm: Option<f64>,
    /// A pose goal: the hand's orientation within this (deg; default 1e-5 rad, TRAC-IK's).
    #[arg(long, conflicts_with_all = ["task", "plan"])]
    pub tolerance_deg: Option<f64>,
    /// A targets file of poses as a path: each goal from the last one's posture on one branch;
    /// the results stop where no continuous solution is found, and say why.
    #[arg(long, requires = "targets")]
    pub path: bool,
    /// Pose goals: a rest posture (deg, one value per joint) a redundant arm moves toward within
    /// its null space once the hand is within the tolerance.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub rest: Vec<f64>,
    /// Results CSV (default: standard output).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Single reach: write the trajectory (.csv or .json).
    #[arg(long, value_name = "FILE")]
    pub trajectory: Option<PathBuf>,
    /// Single reach: plot the hand path and the joints over time (SVG).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// Single reach: write a 3D view of it (one self-contained HTML page; see `bodyschema view`).
    #[arg(long, value_name = "FILE.html")]
    pub view: Option<PathBuf>,
    #[command(flatten)]
    pub meshes: MeshArgs,
    /// Samples of the recorded trajectory (integration steps of a single reach written out). With
    /// --trajectory, --plot or --view the reach takes this many steps instead of --steps, so
    /// the reach printed is the one written.
    #[arg(long, default_value_t = 100)]
    pub trajectory_steps: usize,
}

/// The body `reach` moves, from the command line: the robot (the iCub by default), how it knows
/// itself, the iCub's arms or a chain, the wrists the approach and the rod need, the start
/// posture, the restarts and the relaxation.
fn body(a: &Args) -> anyhow::Result<Body> {
    let mut spec = a.body.spec()?;
    let wants_wrist =
        a.approach.is_some() || a.tool.as_deref().is_some_and(|t| t.starts_with("rod"));
    if a.body.robot().icub_arms() {
        let arms = Arms::parse(&a.arm)?;
        spec.arms = Some(ArmsSpec {
            arms,
            torso: !a.no_torso,
        });
        if wants_wrist {
            let sides: &[&str] = match arms {
                Arms::Right => &["r"],
                Arms::Left => &["l"],
                Arms::Both => &["r", "l"],
            };
            spec.points = sides
                .iter()
                .flat_map(|s| [format!("{s}_palm"), format!("{s}_wrist")])
                .collect();
        }
    } else {
        if a.arm != "right" || a.no_torso {
            bail!("--arm and --no-torso choose the iCub's chains; for other robots use --chain");
        }
        spec.every_chain_point = true;
    }
    spec.restarts = a.restarts;
    let mut body = spec.build()?;
    start_and_timing(a, &mut body, a.tolerance_mm)?;
    Ok(body)
}

/// `--start` (deg; the body checks it) and the relaxation's duration, steps and point
/// tolerance (the body's own unless `tolerance_mm`).
fn start_and_timing(a: &Args, body: &mut Body, tolerance_mm: Option<f64>) -> anyhow::Result<()> {
    if !a.start.is_empty() {
        let q: Vec<f64> = a.start.iter().map(|d| d.to_radians()).collect();
        body.set_start(&q).context("--start")?;
    }
    body.tune(&Tuning {
        tau_s: Some(a.tau),
        steps: Some(a.steps),
        tolerance_mm,
        ..Tuning::default()
    })?;
    Ok(())
}

fn parse_target(v: &[f64], flag: &str) -> anyhow::Result<[f64; 3]> {
    if v.len() != 3 {
        bail!("{flag} takes x,y,z in mm (3 values), got {}", v.len());
    }
    if let Some(x) = v
        .iter()
        .find(|x| !(x.is_finite() && x.abs() <= MAX_TARGET_MM))
    {
        bail!(
            "{flag}: {} is not a finite number within ±{MAX_TARGET_MM:e} mm",
            bodyschema::io::shown(*x)
        );
    }
    Ok([v[0], v[1], v[2]])
}

pub fn run(a: Args) -> anyhow::Result<()> {
    const MAX_RESTARTS: usize = 10_000;
    if a.restarts > MAX_RESTARTS {
        bail!(
            "--restarts {}: at most {MAX_RESTARTS} (each is a posture held in memory and tried in turn)",
            a.restarts
        );
    }
    a.meshes.only_with(a.view.is_some(), "--view")?;
    if let Some(f) = a.task.clone() {
        return task::run_task(&a, &f);
    }
    if let Some(stick) = a.plan {
        return plan::plan(&a, stick);
    }
    if let Some(o) = &a.orientation {
        return pose::reach_pose(&a, o);
    }
    if let Some(f) = &a.targets
        && let Some(goals) = bodyschema::body::targets::read_pose_goals(f)?
    {
        return if a.path {
            pose::reach_pose_path(&a, &goals)
        } else {
            pose::reach_poses(&a, &goals)
        };
    }
    if a.tolerance_deg.is_some() {
        bail!("--tolerance-deg is for pose goals (--orientation, or a targets file of poses)");
    }
    if a.path || !a.rest.is_empty() {
        bail!("--path and --rest are for pose goals (a targets file of poses)");
    }
    let mut body = body(&a)?;
    let rows = point_rows(&a, &body)?;
    if let Some(spec) = &a.tool {
        hold_tool(&a, &mut body, spec, &rows)?;
    }
    // The goals as given (the palms, or the tool's tip and grip), then the approach's wrists.
    let given = body.goals_mm(rows)?;
    let goals = match a.approach.as_deref() {
        None => given.clone(),
        Some("above") => body.with_approach(&given, Approach::Above)?,
        Some("side") => body.with_approach(&given, Approach::Side)?,
        Some(other) => bail!("--approach '{other}' is not one of above, side"),
    };
    let record = a.trajectory.is_some() || a.plot.is_some() || a.view.is_some();
    if record {
        if goals.len() != 1 {
            bail!("--trajectory, --plot and --view are for a single target");
        }
        // The reach printed is the one recorded: both take --trajectory-steps.
        let steps = Tuning {
            steps: Some(a.trajectory_steps),
            ..Tuning::default()
        };
        body.tune(&steps).context("--trajectory-steps")?;
    }
    let results = body.reach_points(&goals)?;
    let csv = results_csv(&body, &goals, &results);
    match &a.out {
        Some(f) => {
            bodyschema::io::write_atomic(f, csv.as_bytes())?;
            let reached = results.iter().filter(|r| r.reached()).count();
            eprintln!(
                "{} targets: {} reached (model residual ≤ {} mm); results in {}",
                results.len(),
                reached,
                a.tolerance_mm.unwrap_or(1.0),
                f.display()
            );
        }
        None if goals.len() == 1 => print_single(&body, &goals, &results[0])?,
        None => print!("{csv}"),
    }
    if record {
        write_recording(&a, &body, &given, &goals, &results[0])?;
    }
    Ok(())
}

/// The targets (mm) of `--targets FILE` or `--target` (and `--target-left` for both arms), one
/// row per goal, a target per goal point.
fn point_rows(a: &Args, body: &Body) -> anyhow::Result<Vec<Vec<[f64; 3]>>> {
    let hands: Vec<String> = body.goal_points().iter().map(|p| p.to_string()).collect();
    if let Some(f) = &a.targets {
        return Ok(bodyschema::body::targets::read_point_targets_mm(f, &hands)?);
    }
    if a.target.is_empty() {
        bail!("give --target x,y,z (mm) or --targets FILE.csv");
    }
    let mut t = vec![parse_target(&a.target, "--target")?];
    if hands.len() == 2 && a.tool.is_none() {
        if a.target_left.is_empty() {
            bail!("--arm both needs --target-left x,y,z as well");
        }
        t.push(parse_target(&a.target_left, "--target-left")?);
    }
    Ok(vec![t])
}

/// `--tool SPEC`: the body holds the tool, its map read (`--tool-schema`) or learnt here.
fn hold_tool(a: &Args, body: &mut Body, spec: &str, rows: &[Vec<[f64; 3]>]) -> anyhow::Result<()> {
    let tool = parse_tool(spec)?;
    body.check_tool(tool)
        .with_context(|| format!("--tool {}", tool.name()))?;
    if rows.iter().any(|r| r.len() != 1) {
        bail!("with --tool, give one target: the tool tip's");
    }
    let map = match &a.tool_schema {
        Some(f) => Schema::load(f)?,
        None => {
            let t = std::time::Instant::now();
            let map = body.learn_tool(tool)?;
            let rmse = map.meta.training.last_test_rmse_mm().unwrap_or(f64::NAN);
            eprintln!(
                "learnt the {} map (6-16-3 logistic) from 4000 practice samples in {:.1} s: test RMSE {rmse:.2} mm",
                tool.name(),
                t.elapsed().as_secs_f64()
            );
            if let Some(f) = &a.save_tool {
                map.save(f)?;
            }
            map
        }
    };
    body.attach_tool(tool, &map)?;
    Ok(())
}

/// `--trajectory`, `--view` and `--plot` of the one reach: its motion recorded as it ran.
fn write_recording(
    a: &Args,
    body: &Body,
    given: &PointGoals,
    goals: &PointGoals,
    result: &PointsReach,
) -> anyhow::Result<()> {
    let rec = body.record_points(goals, 0, result, a.trajectory_steps)?;
    if let Some(f) = &a.trajectory {
        rec.file
            .write_as(f)
            .map_err(|e| anyhow::anyhow!("--trajectory {e}"))?;
        eprintln!("trajectory: {}", f.display());
    }
    if let Some(f) = &a.view {
        let (model, visuals) = a.body.robot.view_model(&a.meshes)?;
        let title = format!("{}: reach", model.name);
        let mut v = bodyschema::view::reach::view(&model, &rec.file, &title)?;
        if let Some(vis) = visuals {
            v.add_robot_visuals(bodyschema::view::RobotId(0), &vis)?;
        }
        v.write_html(f)?;
        eprintln!("view: {}", f.display());
    }
    if let Some(f) = &a.plot {
        // The report's plots draw the body's PMP network (its joints and points).
        let net = &body.twin().body;
        let pts = given
            .points()
            .iter()
            .map(|p| net.point_index(p))
            .collect::<bodyschema::Result<Vec<_>>>()?;
        reach_tables::trajectory_plots(f, net, &rec.trajectory, &pts, "reach")?;
        eprintln!("plot: {}", f.display());
    }
    Ok(())
}
