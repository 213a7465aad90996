//! `bodyschema reach`: relax the body to one target or to every target of a CSV file. A thin
//! edge over [`bodyschema::body::Body`]: it parses the flags and targets, and prints.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use bodyschema::body::{Approach, Body, PointGoals, PointsReach};
use bodyschema::pmp::field::MAX_TARGET_MM;
use bodyschema::pmp::preset::{Arms, Knowledge};
use bodyschema::pmp::task_file::Task;
use bodyschema::pmp::tool::RigidTool;
use bodyschema::pmp::*;
use bodyschema::report::Csv;
use bodyschema::report::reach_tables;
use bodyschema::schema::Schema;

use super::robot::RobotArgs;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Robot (default icub); for the iCub, --arm picks the chains.
    #[command(flatten)]
    pub robot: RobotArgs,
    /// Relax through this learnt schema (safetensors).
    #[arg(long, value_name = "FILE", conflicts_with = "exact")]
    pub schema: Option<PathBuf>,
    /// Relax through the exact kinematics instead of a learnt schema. Without it a built-in
    /// robot uses its shipped schema (the iCub's right arm + torso, the TX90L's links); other
    /// robots need --schema or --exact.
    #[arg(long)]
    pub exact: bool,
    /// iCub: right, left or both (two goals, the torso shared).
    #[arg(long, default_value = "right")]
    pub arm: String,
    /// iCub: freeze the torso (the arm alone reaches).
    #[arg(long)]
    pub no_torso: bool,
    /// One target (mm, root frame): x,y,z. With --arm both, the right hand's.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        value_name = "MM"
    )]
    pub target: Vec<f64>,
    /// With --arm both: the left hand's target (mm).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        value_name = "MM"
    )]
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
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        value_name = "DEG"
    )]
    pub start: Vec<f64>,
    /// Reached when the body model's residual is at most this (mm; default 1, and 0.5 for
    /// every point a pose goal pulls, which puts the hand within about 0.6°).
    #[arg(long)]
    pub tolerance_mm: Option<f64>,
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
    /// With --view and --urdf: draw the robot as capsules, not by its visual meshes.
    #[arg(long, requires = "view")]
    pub no_meshes: bool,
    /// With --view and --urdf: a folder the robot's meshes may also be read from (repeatable);
    /// its package and the ROS package folders of the environment always may.
    #[arg(
        long,
        value_name = "DIR",
        requires = "view",
        conflicts_with = "no_meshes"
    )]
    pub mesh_root: Vec<PathBuf>,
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
    let r = &a.robot;
    let name = r.robot.as_deref().unwrap_or("icub");
    let mut b = match &r.urdf {
        Some(file) => {
            let base = r
                .base
                .as_deref()
                .context("--urdf needs --base LINK (the chain's root link)")?;
            if r.tip.is_empty() {
                bail!("--urdf needs --tip LINK (the effector link)");
            }
            let tips: Vec<&str> = r.tip.iter().map(String::as_str).collect();
            Body::urdf_tips(file, base, &tips)
        }
        None => Body::builtin(name),
    };
    let is_icub = r.urdf.is_none() && bodyschema::body::start::is_icub(name);
    b = match (&a.schema, a.exact) {
        (_, true) => b.exact(),
        (Some(f), false) => b.schema_file(f),
        (None, false)
            if r.urdf.is_none() && bodyschema::schema::shipped::default_for(name).is_some() =>
        {
            b.shipped()
        }
        (None, false) => {
            let robot = RobotArgs {
                robot: Some(name.to_string()),
                ..r.clone()
            };
            bail!(
                "robot '{}' has no shipped schema: give --schema FILE (see `bodyschema train`) or \
                 --exact",
                robot.model()?.name
            )
        }
    };
    let wants_wrist =
        a.approach.is_some() || a.tool.as_deref().is_some_and(|t| t.starts_with("rod"));
    let arms = is_icub && r.chain.is_none();
    if arms {
        let arms = Arms::parse(&a.arm)?;
        b = b.arms(arms, !a.no_torso);
        if wants_wrist {
            let sides: &[&str] = match arms {
                Arms::Right => &["r"],
                Arms::Left => &["l"],
                Arms::Both => &["r", "l"],
            };
            let pts: Vec<String> = sides
                .iter()
                .flat_map(|s| [format!("{s}_palm"), format!("{s}_wrist")])
                .collect();
            b = b.points(&pts.iter().map(String::as_str).collect::<Vec<_>>());
        }
    } else {
        if a.arm != "right" || a.no_torso {
            bail!("--arm and --no-torso choose the iCub's chains; for other robots use --chain");
        }
        if let Some(c) = &r.chain {
            b = b.chain(c);
        }
        if !r.points.is_empty() {
            b = b.points(&r.points.iter().map(String::as_str).collect::<Vec<_>>());
        }
        b = b.every_chain_point();
    }
    let mut body = b.restarts(a.restarts).build()?;
    start_and_timing(a, &mut body)?;
    Ok(body)
}

/// `--start` (deg; the body checks it) and the relaxation's duration, steps and tolerance
/// (the body's own tolerance unless `--tolerance-mm`).
fn start_and_timing(a: &Args, body: &mut Body) -> anyhow::Result<()> {
    if !a.start.is_empty() {
        let q: Vec<f64> = a.start.iter().map(|d| d.to_radians()).collect();
        body.set_start(&q).context("--start")?;
    }
    let mut relax = body.relax_params().clone();
    relax.time_base = TimeBase::minimum_jerk(a.tau)?;
    relax.steps = a.steps;
    if let Some(t) = a.tolerance_mm {
        relax.reach_tolerance_mm = t;
    }
    body.set_relax_params(relax)?;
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

fn run_task(a: &Args, file: &Path) -> anyhow::Result<()> {
    let task = Task::load(file)?;
    let net = &task.network;
    let truth = task.exact_twin()?;
    let mut relax = Relaxation::new(net);
    let mut traj = Trajectory::default();
    let mut params = task.params.clone();
    if a.view.is_some() {
        bail!(
            "--view draws a reach of a named robot; for a task file, write --trajectory and run `bodyschema view FILE --robot ...`"
        );
    }
    let record = a.trajectory.is_some() || a.plot.is_some();
    if record {
        params.steps = a.trajectory_steps;
    }
    let t = std::time::Instant::now();
    let s = relax.relax(
        &task.fields,
        &task.start,
        &params,
        record.then_some(&mut traj),
    )?;
    let us = t.elapsed().as_secs_f64() * 1e6;
    let mut tws = truth.workspace();
    truth.positions(&mut tws, relax.posture())?;
    match s.verdict {
        Verdict::Reached => println!("reached (body model residual {:.4} mm)", s.residual_mm),
        Verdict::OutOfReach { residual_mm } => {
            println!("out of reach: the body's best is {residual_mm:.2} mm from a goal (model)")
        }
    }
    for g in &task.fields.attractors {
        let p = g.point;
        let m = &relax.points()[3 * p..3 * p + 3];
        let tr = &tws.x[3 * p..3 * p + 3];
        let d = (0..3)
            .map(|k| (tr[k] - g.target[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        println!(
            "  {}: target ({:.2}, {:.2}, {:.2}) mm, model ({:.2}, {:.2}, {:.2}), true ({:.2}, {:.2}, {:.2}): {d:.3} mm",
            net.points[p],
            g.target[0],
            g.target[1],
            g.target[2],
            m[0],
            m[1],
            m[2],
            tr[0],
            tr[1],
            tr[2]
        );
    }
    println!("  final joints (deg):");
    for (j, v) in net.joints.iter().zip(relax.posture()) {
        println!("    {j:<18} {:9.3}", v.to_degrees());
    }
    println!("  {} steps, {us:.1} µs", s.steps);
    if let Some(f) = &a.trajectory {
        let targets: Vec<(String, [f64; 3])> = task
            .fields
            .attractors
            .iter()
            .map(|g| (net.points[g.point].clone(), g.target.into()))
            .collect();
        traj.to_file(net, None, None, &targets)
            .write_as(f)
            .map_err(|e| anyhow::anyhow!("--trajectory {e}"))?;
        eprintln!("trajectory: {}", f.display());
    }
    if let Some(f) = &a.plot {
        let pts: Vec<usize> = task.fields.attractors.iter().map(|g| g.point).collect();
        reach_tables::trajectory_plots(f, net, &traj, &pts, "reach")?;
        eprintln!("plot: {}", f.display());
    }
    Ok(())
}

/// `--orientation`: one pose goal through the front door ([`bodyschema::body::Body`]).
/// The body for pose goals: the robot and arm chosen, known as asked, with its hand's markers,
/// the relaxation options and the start posture applied.
fn pose_body(a: &Args) -> anyhow::Result<bodyschema::body::Body> {
    use bodyschema::body::Body;
    let r = &a.robot;
    let mut builder = match (&r.robot, &r.urdf) {
        (_, Some(f)) => {
            let base = r.base.as_deref().context("--urdf needs --base LINK")?;
            let [tip] = r.tip.as_slice() else {
                bail!("pose goals with --urdf take one --tip LINK: the hand");
            };
            Body::urdf(f, base, tip)
        }
        (name, None) => {
            let name = name.as_deref().unwrap_or("icub");
            let mut b = Body::builtin(name);
            if let Some(c) = &r.chain {
                b = b.chain(c);
            } else if name.starts_with("icub") {
                let side = match a.arm.as_str() {
                    "right" => "right",
                    "left" => "left",
                    other => bail!("pose goals: --arm {other}: one arm, right or left"),
                };
                b = b.chain(&if a.no_torso {
                    format!("{side}_arm")
                } else {
                    format!("{side}_arm_torso")
                });
            }
            b
        }
    };
    builder = match (&a.schema, a.exact) {
        (Some(f), _) => builder.schema_file(f),
        (None, true) => builder.exact(),
        (None, false) => builder.shipped(),
    };
    let mut body = builder.pose_goals(0.1).restarts(a.restarts).build()?;
    start_and_timing(a, &mut body)?;
    Ok(body)
}

/// Reads pose goals from a targets CSV whose header has x, y, z (mm) and either qw, qx, qy,
/// qz (a full pose) or axis, toward_x, toward_y, toward_z (one hand axis pointing); `None`
/// when the header names no orientation (a file of positions).
/// Reaches every pose goal of a targets CSV on all cores; one result row per goal.
fn reach_poses(a: &Args, goals: &[bodyschema::body::PoseGoal]) -> anyhow::Result<()> {
    let body = pose_body(a)?;
    let results = body.reach_pose(goals)?;
    let mut header: Vec<String> = ["target", "x_mm", "y_mm", "z_mm"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    header.extend(body.joint_names().iter().map(|j| format!("{j}_deg")));
    header.extend(
        [
            "residual_mm",
            "orientation_error_deg",
            "true_error_mm",
            "true_orientation_error_deg",
            "verdict",
            "restarts",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    let hs: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut csv = Csv::new(&hs);
    for (i, (g, r)) in goals.iter().zip(&results).enumerate() {
        let mut row = vec![i.to_string()];
        row.extend(g.position_m.iter().map(|v| format!("{:.4}", v * 1e3)));
        row.extend(r.reach.q.iter().map(|v| format!("{:.5}", v.to_degrees())));
        row.push(format!("{:.4}", r.reach.residual_m * 1e3));
        row.push(format!("{:.4}", r.orientation_error_rad.to_degrees()));
        row.push(format!("{:.4}", r.reach.true_miss_m(g.position_m) * 1e3));
        row.push(format!("{:.4}", r.true_orientation_error_rad.to_degrees()));
        row.push(
            if r.reach.reached() {
                "reached"
            } else {
                "out_of_reach"
            }
            .into(),
        );
        row.push(r.reach.restarts.to_string());
        csv.row(&row);
    }
    let text = csv.finish();
    match &a.out {
        Some(f) => {
            bodyschema::io::write_atomic(f, text.as_bytes())?;
            let within = results
                .iter()
                .zip(goals)
                .filter(|(r, g)| r.within(g, 1.0, 1.0))
                .count();
            eprintln!(
                "{} pose goals: {} reached in the body model, {} within 1 mm and 1° by the \
                 description; results in {}",
                goals.len(),
                results.iter().filter(|r| r.reach.reached()).count(),
                within,
                f.display()
            );
        }
        None => print!("{text}"),
    }
    Ok(())
}

fn reach_pose(a: &Args, orientation: &str) -> anyhow::Result<()> {
    use bodyschema::body::PoseGoal;
    use bodyschema::pmp::orientation::Orientation;
    let orientation = Orientation::parse(orientation).context("--orientation")?;
    let target = parse_target(&a.target, "--target")?;
    let body = pose_body(a)?;
    let goal = PoseGoal {
        position_m: target.map(|v| v * 1e-3),
        orientation,
    };
    let p = body
        .reach_pose(std::slice::from_ref(&goal))?
        .pop()
        .expect("one goal, one result");
    let names = body.joint_names();
    println!(
        "{} ({} joints, {}), pose goal at {:?} mm",
        body.chain().name(),
        body.dof(),
        match body.knowledge() {
            Knowledge::Exact => "exact",
            Knowledge::Schema(_) => "schema",
        },
        target
    );
    let verdict = match p.reach.verdict {
        Verdict::Reached => "reached".to_string(),
        Verdict::OutOfReach { residual_mm } => format!("out of reach ({residual_mm:.3} mm)"),
    };
    println!(
        "  {verdict} after {} restart(s): body model {:.3} mm, {:.3} deg; description {:.3} mm, {:.3} deg",
        p.reach.restarts,
        p.reach.residual_m * 1e3,
        p.orientation_error_rad.to_degrees(),
        p.reach.true_miss_m(goal.position_m) * 1e3,
        p.true_orientation_error_rad.to_degrees()
    );
    let chain = body.chain();
    for ((n, q), &j) in names.iter().zip(&p.reach.q).zip(chain.joint_indices()) {
        if chain.model().joints[j].kind.is_rotational() {
            println!("  {n:>20} {:>9.3} deg", q.to_degrees());
        } else {
            println!("  {n:>20} {:>9.4} m", q);
        }
    }
    Ok(())
}

pub fn run(a: Args) -> anyhow::Result<()> {
    const MAX_RESTARTS: usize = 10_000;
    if a.restarts > MAX_RESTARTS {
        bail!(
            "--restarts {}: at most {MAX_RESTARTS} (each is a posture held in memory and tried in turn)",
            a.restarts
        );
    }
    if let Some(f) = a.task.clone() {
        return run_task(&a, &f);
    }
    if let Some(stick) = a.plan {
        return plan(&a, stick);
    }
    if let Some(o) = &a.orientation {
        return reach_pose(&a, o);
    }
    if let Some(f) = &a.targets
        && let Some(goals) = bodyschema::body::targets::read_pose_goals(f)?
    {
        return reach_poses(&a, &goals);
    }
    let mut body = body(&a)?;
    let hands: Vec<String> = body.goal_points().iter().map(|p| p.to_string()).collect();
    let rows = if let Some(f) = &a.targets {
        bodyschema::body::targets::read_point_targets_mm(f, &hands)?
    } else if !a.target.is_empty() {
        let mut t = vec![parse_target(&a.target, "--target")?];
        if hands.len() == 2 && a.tool.is_none() {
            if a.target_left.is_empty() {
                bail!("--arm both needs --target-left x,y,z as well");
            }
            t.push(parse_target(&a.target_left, "--target-left")?);
        }
        vec![t]
    } else {
        bail!("give --target x,y,z (mm) or --targets FILE.csv");
    };
    if let Some(spec) = &a.tool {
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
        let mut relax = body.relax_params().clone();
        relax.steps = a.trajectory_steps;
        body.set_relax_params(relax).context("--trajectory-steps")?;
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
        let rec = body.record_points(&goals, 0, &results[0], a.trajectory_steps)?;
        if let Some(f) = &a.trajectory {
            rec.file
                .write_as(f)
                .map_err(|e| anyhow::anyhow!("--trajectory {e}"))?;
            eprintln!("trajectory: {}", f.display());
        }
        if let Some(f) = &a.view {
            let (model, visuals) = a.robot.view_model(a.no_meshes, &a.mesh_root)?;
            let title = format!("{}: reach", model.name);
            let mut v = bodyschema::view::reach::view(&model, &rec.file, &title)?;
            if let Some(vis) = visuals {
                v.add_robot_visuals(bodyschema::view::RobotId(0), &vis)?;
            }
            v.write_html(f)?;
            eprintln!("view: {}", f.display());
        }
        if let Some(f) = &a.plot {
            let net = &body.twin().body;
            let pts = given
                .points()
                .iter()
                .map(|p| net.point_index(p))
                .collect::<bodyschema::Result<Vec<_>>>()?;
            reach_tables::trajectory_plots(f, net, &rec.trajectory, &pts, "reach")?;
            eprintln!("plot: {}", f.display());
        }
    }
    Ok(())
}

/// Parses `--tool stick|rod[:MM]`.
fn parse_tool(spec: &str) -> anyhow::Result<RigidTool> {
    let (kind, len) = match spec.split_once(':') {
        Some((k, l)) => (
            k,
            Some(
                l.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite() && *v > 0.0)
                    .with_context(|| format!("--tool {spec}: '{l}' is not a length in mm"))?,
            ),
        ),
        None => (spec, None),
    };
    Ok(match kind {
        "stick" => RigidTool::Stick {
            beyond_mm: len.unwrap_or(200.0),
        },
        "rod" => RigidTool::Rod {
            length_mm: len.unwrap_or(150.0),
        },
        other => bail!("--tool '{other}' is not stick or rod"),
    })
}

fn mm(x: [f64; 3]) -> [f64; 3] {
    x.map(|v| v * 1e3)
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

fn results_csv(body: &Body, goals: &PointGoals, results: &[PointsReach]) -> String {
    let points = goals.points();
    let mut header: Vec<String> = vec!["target".into()];
    for p in points {
        for ax in ["x", "y", "z"] {
            header.push(format!("{p}_target_{ax}_mm"));
        }
    }
    for j in body.joint_names() {
        header.push(format!("{j}_deg"));
    }
    for p in points {
        for ax in ["x", "y", "z"] {
            header.push(format!("{p}_reached_{ax}_mm"));
        }
    }
    for p in points {
        header.push(format!("{p}_true_error_mm"));
    }
    for h in ["residual_mm", "verdict", "steps", "restarts", "time_us"] {
        header.push(h.into());
    }
    let hs: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut csv = Csv::new(&hs);
    for (i, r) in results.iter().enumerate() {
        let targets = goals.targets_mm(i);
        let mut row = vec![i.to_string()];
        row.extend(targets.iter().flatten().map(|v| format!("{v:.4}")));
        row.extend(r.q.iter().map(|v| format!("{:.5}", v.to_degrees())));
        row.extend(
            r.points_m
                .iter()
                .flat_map(|x| mm(*x))
                .map(|v| format!("{v:.4}")),
        );
        for (t, x) in targets.iter().zip(&r.true_points_m) {
            row.push(format!("{:.4}", dist(mm(*x), *t)));
        }
        row.push(format!("{:.4}", r.residual_m * 1e3));
        row.push(
            if r.reached() {
                "reached"
            } else {
                "out_of_reach"
            }
            .into(),
        );
        row.push(r.steps.to_string());
        row.push(r.restarts.to_string());
        row.push(format!("{:.1}", r.time_s * 1e6));
        csv.row(&row);
    }
    csv.finish()
}

fn print_single(body: &Body, goals: &PointGoals, r: &PointsReach) -> anyhow::Result<()> {
    let learnt = matches!(body.knowledge(), Knowledge::Schema(_));
    match r.verdict {
        Verdict::Reached => println!("reached (body model residual {:.4} mm)", r.residual_m * 1e3),
        Verdict::OutOfReach { residual_mm } => {
            println!("out of reach: the body's best is {residual_mm:.2} mm from the goal (model)")
        }
    }
    for (k, p) in goals.points().iter().enumerate() {
        let t = goals.targets_mm(0)[k];
        let (m, tr) = (mm(r.points_m[k]), mm(r.true_points_m[k]));
        println!(
            "  {p}: target ({:.2}, {:.2}, {:.2}) mm, {} ({:.2}, {:.2}, {:.2}){}",
            t[0],
            t[1],
            t[2],
            if learnt { "schema" } else { "reached" },
            m[0],
            m[1],
            m[2],
            if learnt {
                format!(
                    ", true ({:.2}, {:.2}, {:.2}): {:.3} mm from the target",
                    tr[0],
                    tr[1],
                    tr[2],
                    dist(tr, t)
                )
            } else {
                String::new()
            }
        );
    }
    // Where the network extrapolates, its "reached" is not to be trusted: say so.
    for e in body.extrapolations(&r.q)? {
        let x = e.at_mm;
        println!(
            "  note: {} ends at ({:.0}, {:.0}, {:.0}) mm, outside the volume its schema was \
             learnt in ({:?} mm): the schema extrapolates there (reach --plan declines such goals)",
            e.point, x[0], x[1], x[2], e.box_mm
        );
    }
    println!("  final joints (deg):");
    for (j, v) in body.joint_names().iter().zip(&r.q) {
        println!("    {j:<18} {:9.3}", v.to_degrees());
    }
    println!(
        "  {} steps, {} imagined restarts, {:.1} µs",
        r.steps,
        r.restarts,
        r.time_s * 1e6
    );
    Ok(())
}

/// `reach --plan`: which means reaches the target, imagined.
fn plan(a: &Args, stick_mm: f64) -> anyhow::Result<()> {
    use bodyschema::tasks::planner::ReachPlanner;
    let super::robot::KnownRobot {
        model,
        is_icub,
        knowledge,
        ..
    } = super::robot::known_robot(&a.robot, a.schema.as_deref(), a.exact)?;
    if !is_icub {
        bail!("--plan chooses among the iCub's arms, torso and a stick; this robot has one chain");
    }
    if !(stick_mm.is_finite() && stick_mm >= 0.0) {
        bail!(
            "--plan {}: the stick length must be 0 (no stick) or a length in mm",
            bodyschema::io::shown(stick_mm)
        );
    }
    if a.target.is_empty() {
        bail!("--plan needs --target x,y,z (mm)");
    }
    let goal = parse_target(&a.target, "--target")?;
    let planner = ReachPlanner::icub(&model, &knowledge, (stick_mm > 0.0).then_some(stick_mm), 1)?;
    let p = planner.plan(goal)?;
    for (i, m) in p.tried.iter().enumerate() {
        println!(
            "{:<40} {:>12}  residual {:>9.3} mm  {}{}",
            m.means.describe(),
            if m.verdict == Verdict::Reached {
                "reached"
            } else {
                "out of reach"
            },
            m.residual_mm,
            if m.within_schema {
                "inside the learnt volume"
            } else {
                "outside the learnt volume"
            },
            if p.chosen == Some(i) {
                "  <= chosen"
            } else {
                ""
            }
        );
    }
    match planner.executed(&p, goal)? {
        Some((x, e)) => println!(
            "chosen: {}; on the true body it ends at ({:.2}, {:.2}, {:.2}) mm, {e:.3} mm from the target",
            p.tried[p.chosen.unwrap_or(0)].means.describe(),
            x[0],
            x[1],
            x[2]
        ),
        None => println!(
            "no means reaches ({:.1}, {:.1}, {:.1}) mm",
            goal[0], goal[1], goal[2]
        ),
    }
    Ok(())
}
