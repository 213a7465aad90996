//! `bodyschema reach`: relax the body to one target or to every target of a CSV file.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use bodyschema::pmp::batch::{BatchParams, Goal, ReachResult, reach_all};
use bodyschema::pmp::preset::{self, Arms, IcubAdmittance, Knowledge, Twin};
use bodyschema::pmp::task::Task;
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
    /// Relax through the exact kinematics instead of a learnt schema. Default for robots without
    /// a shipped schema; the iCub's default is its shipped right arm + torso schema.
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
    #[arg(long, value_name = "STICK_MM", num_args = 0..=1, default_missing_value = "200")]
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
    #[arg(long, value_name = "ORIENTATION", requires = "target", conflicts_with_all = ["tool", "approach", "task", "targets", "plan", "trajectory", "plot", "target_left", "points"])]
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
    /// Samples of the recorded trajectory (integration steps of a single reach written out).
    #[arg(long, default_value_t = 100)]
    pub trajectory_steps: usize,
}

/// What `reach` relaxes: the body, its exact twin, the goal points and the start posture.
pub struct Setup {
    pub twin: Twin,
    pub points: Vec<String>,
    pub q0: Vec<f64>,
    pub learnt: bool,
    /// The hands (body point index) and the volume each one's schema was learnt in (mm).
    pub known: Vec<(usize, Option<bodyschema::tasks::known::Box6>)>,
}

pub fn setup(a: &Args) -> anyhow::Result<Setup> {
    let super::robot::Body {
        robot,
        model,
        is_icub,
        knowledge,
    } = super::robot::body(&a.robot, a.schema.as_deref(), a.exact)?;
    let wants_wrist =
        a.approach.is_some() || a.tool.as_deref().is_some_and(|t| t.starts_with("rod"));
    let (twin, points) = if is_icub && robot.chain.is_none() {
        let arms = Arms::parse(&a.arm)?;
        let sides: &[char] = match arms {
            Arms::Right => &['r'],
            Arms::Left => &['l'],
            Arms::Both => &['r', 'l'],
        };
        let mut exact_pts = Vec::new();
        for s in sides {
            exact_pts.push(format!("{s}_palm"));
            if wants_wrist {
                exact_pts.push(format!("{s}_wrist"));
            }
        }
        let ep: Vec<&str> = exact_pts.iter().map(String::as_str).collect();
        let twin = preset::icub_twin(
            &model,
            arms,
            &knowledge,
            IcubAdmittance::default(),
            !a.no_torso,
            &ep,
        )?;
        let palms: Vec<String> = sides.iter().map(|s| format!("{s}_palm")).collect();
        (twin, palms)
    } else {
        if a.arm != "right" || a.no_torso {
            bail!("--arm and --no-torso choose the iCub's chains; for other robots use --chain");
        }
        let chain = robot.chain()?;
        let twin = preset::chain_twin(&chain, &knowledge)?;
        let first = twin.body.points[0].clone();
        (twin, vec![first])
    };
    if wants_wrist {
        for p in &points {
            let w = p.replace("_palm", "_wrist");
            if !twin.body.points.contains(&w) {
                bail!(
                    "--approach and --tool rod need the wrist point '{w}', which the body does \
                     not give (its points: {}); use --exact or a schema learnt with --points \
                     {p},{w}",
                    twin.body.points.join(", ")
                );
            }
        }
    }
    let q0 = if a.start.is_empty() {
        if is_icub {
            preset::icub_start(&twin.body)
        } else {
            twin.body
                .limits
                .iter()
                .zip(&twin.body.joints)
                .map(|(l, j)| {
                    let idx = model.joint_index(j).expect("joint of the model");
                    let h = model.joints[idx].home;
                    if l.contains(h) { h } else { l.mid() }
                })
                .collect()
        }
    } else {
        a.start.iter().map(|d| d.to_radians()).collect()
    };
    twin.body.check_posture(&q0).context("--start")?;
    let mut known = Vec::new();
    if let Knowledge::Schema(schema) = &knowledge {
        let (right, left) = bodyschema::tasks::known::icub_arms(&knowledge);
        for (k, p) in twin.body.points.iter().enumerate() {
            let b = if !is_icub {
                bodyschema::schema::eval::training_box_mm(schema)
            } else if p.starts_with("r_") {
                right
            } else if p.starts_with("l_") {
                left
            } else {
                continue;
            };
            known.push((k, b));
        }
    }
    Ok(Setup {
        learnt: !matches!(knowledge, Knowledge::Exact),
        twin,
        points,
        q0,
        known,
    })
}

fn parse_target(v: &[f64], flag: &str) -> anyhow::Result<[f64; 3]> {
    if v.len() != 3 {
        bail!("{flag} takes x,y,z in mm (3 values), got {}", v.len());
    }
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        bail!("{flag}: {x} is not a finite number");
    }
    Ok([v[0], v[1], v[2]])
}

/// Reads a targets CSV: header, then one row per goal.
pub fn read_targets(path: &Path, points: &[String]) -> anyhow::Result<Vec<Goal>> {
    let text = bodyschema::io::read_text(path, bodyschema::io::DATA_LIMIT, "targets file")?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines
        .next()
        .with_context(|| format!("{}: empty file (a header is needed)", path.display()))?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |name: &str| cols.iter().position(|c| *c == name);
    let mut idx = Vec::new();
    for p in points {
        for ax in ["x", "y", "z"] {
            let named = format!("{p}_{ax}");
            let i = find(&named)
                .or_else(|| if points.len() == 1 { find(ax) } else { None })
                .with_context(|| {
                    format!(
                        "{}: no column '{named}'{} in the header [{}]",
                        path.display(),
                        if points.len() == 1 {
                            format!(" or '{ax}'")
                        } else {
                            String::new()
                        },
                        cols.join(", ")
                    )
                })?;
            idx.push(i);
        }
    }
    let mut goals = Vec::new();
    for (n, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let mut targets = Vec::new();
        for (p, chunk) in points.iter().zip(idx.chunks(3)) {
            let mut t = [0.0; 3];
            for (k, &c) in chunk.iter().enumerate() {
                let cell = cells.get(c).with_context(|| {
                    format!(
                        "{}, line {}: only {} cells",
                        path.display(),
                        n + 1,
                        cells.len()
                    )
                })?;
                let v: f64 = cell.parse().ok().filter(|v: &f64| v.is_finite()).with_context(|| {
                    format!(
                        "{}, line {}, column '{}': '{cell}' is not a finite number (mm) for {p}",
                        path.display(),
                        n + 1,
                        cols[c]
                    )
                })?;
                t[k] = v;
            }
            targets.push(t);
        }
        goals.push(Goal { targets });
    }
    if goals.is_empty() {
        bail!("{}: no target rows", path.display());
    }
    Ok(goals)
}

/// The wrist attractor's target for an approach direction: the palm target displaced by the
/// palm–wrist distance of the start posture.
fn approach_offset(kind: &str, palm: &str, d: f64) -> anyhow::Result<[f64; 3]> {
    let left = palm.starts_with("l_");
    match kind {
        "above" => Ok([0.0, 0.0, d]),
        // Beside the palm, outward: the iCub root frame's y points to the robot's right.
        "side" => Ok([0.0, if left { -d } else { d }, 0.0]),
        other => bail!("--approach '{other}' is not one of above, side"),
    }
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
        write_trajectory(f, net, &traj, &record_of(net, &traj, None, None, &targets))?;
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
    let mut relax = body.relax_params().clone();
    relax.time_base = TimeBase::minimum_jerk(a.tau)?;
    relax.steps = a.steps;
    if let Some(t) = a.tolerance_mm {
        relax.reach_tolerance_mm = t;
    }
    body.set_relax_params(relax)?;
    if !a.start.is_empty() {
        let q: Vec<f64> = a.start.iter().map(|d| d.to_radians()).collect();
        if q.len() != body.dof() {
            bail!(
                "--start has {} values; the chain {} has {} joints ({})",
                q.len(),
                body.chain().name(),
                body.dof(),
                body.joint_names().join(", ")
            );
        }
        body.set_start(&q)?;
    }
    Ok(body)
}

/// Reads pose goals from a targets CSV whose header has x, y, z (mm) and either qw, qx, qy,
/// qz (a full pose) or axis, toward_x, toward_y, toward_z (one hand axis pointing); `None`
/// when the header names no orientation (a file of positions).
fn read_pose_targets(path: &Path) -> anyhow::Result<Option<Vec<bodyschema::body::PoseGoal>>> {
    use bodyschema::body::PoseGoal;
    use bodyschema::pmp::pose::Orientation;
    let text = bodyschema::io::read_text(path, bodyschema::io::DATA_LIMIT, "targets file")?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        bail!("{}: empty file (a header is needed)", path.display());
    };
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |name: &str| cols.iter().position(|c| *c == name);
    let full = ["qw", "qx", "qy", "qz"].map(find);
    let axis = ["axis", "toward_x", "toward_y", "toward_z"].map(find);
    let (full, axis) = (
        full.iter().all(Option::is_some),
        axis.iter().all(Option::is_some),
    );
    if !full && !axis {
        return Ok(None);
    }
    if full && axis {
        bail!(
            "{}: the header names both a quaternion (qw, qx, qy, qz) and an axis (axis, \
             toward_*): give one",
            path.display()
        );
    }
    let position = ["x", "y", "z"].map(find);
    if position.iter().any(Option::is_none) {
        bail!(
            "{}: a pose goal file needs the columns x, y, z (mm) beside its orientation; the \
             header is [{}]",
            path.display(),
            cols.join(", ")
        );
    }
    let mut goals = Vec::new();
    for (n, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let at = |c: usize| -> anyhow::Result<&str> {
            cells.get(c).copied().with_context(|| {
                format!(
                    "{}, line {}: only {} cells",
                    path.display(),
                    n + 1,
                    cells.len()
                )
            })
        };
        let num = |c: usize| -> anyhow::Result<f64> {
            let cell = at(c)?;
            cell.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && v.abs() <= 1e6)
                .with_context(|| {
                    format!(
                        "{}, line {}, column '{}': '{cell}' is not a finite number within ±1e6",
                        path.display(),
                        n + 1,
                        cols[c]
                    )
                })
        };
        let p = position.map(|c| c.expect("checked"));
        let position_m = [num(p[0])? * 1e-3, num(p[1])? * 1e-3, num(p[2])? * 1e-3];
        let orientation = if full {
            let q: Vec<f64> = ["qw", "qx", "qy", "qz"]
                .iter()
                .map(|c| num(find(c).expect("checked")))
                .collect::<anyhow::Result<_>>()?;
            Orientation::quaternion([q[0], q[1], q[2], q[3]])
        } else {
            let d: Vec<f64> = ["toward_x", "toward_y", "toward_z"]
                .iter()
                .map(|c| num(find(c).expect("checked")))
                .collect::<anyhow::Result<_>>()?;
            let a = at(find("axis").expect("checked"))?;
            Orientation::parse(&format!("{a}:{},{},{}", d[0], d[1], d[2]))
        }
        .with_context(|| format!("{}, line {}", path.display(), n + 1))?;
        goals.push(PoseGoal {
            position_m,
            orientation,
        });
    }
    if goals.is_empty() {
        bail!("{}: no target rows", path.display());
    }
    Ok(Some(goals))
}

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
    use bodyschema::pmp::pose::Orientation;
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
        && let Some(goals) = read_pose_targets(f)?
    {
        return reach_poses(&a, &goals);
    }
    let mut s = setup(&a)?;
    let mut goals = if let Some(f) = &a.targets {
        read_targets(f, &s.points)?
    } else if !a.target.is_empty() {
        let mut t = vec![parse_target(&a.target, "--target")?];
        if s.points.len() == 2 && a.tool.is_none() {
            if a.target_left.is_empty() {
                bail!("--arm both needs --target-left x,y,z as well");
            }
            t.push(parse_target(&a.target_left, "--target-left")?);
        }
        vec![Goal { targets: t }]
    } else {
        bail!("give --target x,y,z (mm) or --targets FILE.csv");
    };
    if let Some(spec) = &a.tool {
        let (tool, grip) = attach_tool(&a, &mut s, spec)?;
        for g in &mut goals {
            if g.targets.len() != 1 {
                bail!("with --tool, give one target: the tool tip's");
            }
            if let Some(gr) = grip {
                g.targets.push(gr);
            }
        }
        s.points = vec![tool.tip_point()];
        if grip.is_some() {
            s.points.push("grip".into());
        }
    }
    let net = &s.twin.body;
    let mut points = s.points.clone();
    if let Some(kind) = &a.approach {
        // Wrist targets from the start posture's palm–wrist distance.
        let mut ws = s.twin.truth.workspace();
        s.twin.truth.positions(&mut ws, &s.q0)?;
        let mut offsets = Vec::new();
        for p in &s.points {
            let w = p.replace("_palm", "_wrist");
            let (ip, iw) = (net.point_index(p)?, net.point_index(&w)?);
            let d = (0..3)
                .map(|k| (ws.x[3 * ip + k] - ws.x[3 * iw + k]).powi(2))
                .sum::<f64>()
                .sqrt();
            offsets.push(approach_offset(kind, p, d)?);
            points.push(w);
        }
        for g in &mut goals {
            let extra: Vec<[f64; 3]> = g
                .targets
                .iter()
                .zip(&offsets)
                .map(|(t, o)| [t[0] + o[0], t[1] + o[1], t[2] + o[2]])
                .collect();
            g.targets.extend(extra);
        }
    }
    let relax = RelaxParams {
        time_base: TimeBase::minimum_jerk(a.tau)?,
        steps: a.steps,
        reach_tolerance_mm: a.tolerance_mm.unwrap_or(1.0),
        ..Default::default()
    };
    let params = BatchParams {
        relax: relax.clone(),
        points: points.clone(),
        stiffness: Stiffness::Isotropic(1.0),
        joint_field: JointField::default(),
        restarts: net.random_postures(a.restarts, 1),
    };
    let results = reach_all(net, &goals, &s.q0, &params)?;
    let point_idx: Vec<usize> = points
        .iter()
        .map(|p| net.point_index(p))
        .collect::<bodyschema::Result<_>>()?;
    let csv = results_csv(&s, &points, &point_idx, &goals, &results)?;
    match &a.out {
        Some(f) => {
            bodyschema::io::write_atomic(f, csv.as_bytes())?;
            let reached = results
                .iter()
                .filter(|r| r.verdict == Verdict::Reached)
                .count();
            eprintln!(
                "{} targets: {} reached (model residual ≤ {} mm); results in {}",
                results.len(),
                reached,
                a.tolerance_mm.unwrap_or(1.0),
                f.display()
            );
        }
        None if goals.len() == 1 => print_single(&s, &points, &point_idx, &goals[0], &results[0])?,
        None => print!("{csv}"),
    }
    if a.trajectory.is_some() || a.plot.is_some() || a.view.is_some() {
        if goals.len() != 1 {
            bail!("--trajectory, --plot and --view are for a single target");
        }
        let attractors = points
            .iter()
            .zip(&goals[0].targets)
            .map(|(p, t)| Attractor::new(net, p, *t, Stiffness::Isotropic(1.0)))
            .collect::<bodyschema::Result<Vec<_>>>()?;
        let fields = Fields {
            attractors,
            joint: JointField::default(),
        };
        let mut rp = relax.clone();
        rp.steps = a.trajectory_steps;
        let mut traj = Trajectory::default();
        // The recorded run starts where the reported one did (a restart's posture if one won).
        let start = match results[0].start {
            Some(i) => params.restarts[i].clone(),
            None => s.q0.clone(),
        };
        Relaxation::new(net).relax(&fields, &start, &rp, Some(&mut traj))?;
        let targets: Vec<(String, [f64; 3])> = points
            .iter()
            .cloned()
            .zip(goals[0].targets.iter().copied())
            .collect();
        let knowledge = if s.learnt {
            "its schema"
        } else {
            "its exact kinematics"
        };
        let mut record = record_of(
            net,
            &traj,
            robot_source(&a.robot),
            Some(knowledge.to_string()),
            &targets,
        );
        for (k, b) in &s.known {
            if let Some(b) = b {
                record.trusted_box_mm.insert(net.points[*k].clone(), *b);
            }
        }
        if let Some(f) = &a.trajectory {
            write_trajectory(f, net, &traj, &record)?;
            eprintln!("trajectory: {}", f.display());
        }
        if let Some(f) = &a.view {
            let model = super::robot::body(&a.robot, None, true)?.model;
            let title = format!("{}: reach", model.name);
            let v = bodyschema::view::reach::view(&model, &record, &title)?;
            v.write_html(f)?;
            eprintln!("view: {}", f.display());
        }
        if let Some(f) = &a.plot {
            reach_tables::trajectory_plots(f, net, &traj, &point_idx[..s.points.len()], "reach")?;
            eprintln!("plot: {}", f.display());
        }
    }
    Ok(())
}

/// Adds the tool (and, for the stick, the grip) to the body and its twin; returns the tool and the
/// grip vector to hold.
fn attach_tool(
    a: &Args,
    s: &mut Setup,
    spec: &str,
) -> anyhow::Result<(RigidTool, Option<[f64; 3]>)> {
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
    let tool = match kind {
        "stick" => RigidTool::Stick {
            beyond_mm: len.unwrap_or(200.0),
        },
        "rod" => RigidTool::Rod {
            length_mm: len.unwrap_or(150.0),
        },
        other => bail!("--tool '{other}' is not stick or rod"),
    };
    for p in tool.held_at() {
        if !s.twin.body.points.iter().any(|x| x == p) {
            bail!(
                "--tool {kind} is held at '{p}', which the body does not give (points: {}){}",
                s.twin.body.points.join(", "),
                if kind == "stick" {
                    "; use --arm both"
                } else {
                    "; use --exact or a schema with the wrist"
                }
            );
        }
    }
    let schema = match &a.tool_schema {
        Some(f) => Schema::load(f)?,
        None => {
            let t = std::time::Instant::now();
            let schema = bodyschema::pmp::tool::learn_on(tool, &s.twin.truth, &s.q0, 1)?;
            let rmse = schema.meta.training["history"]
                .as_array()
                .and_then(|h| h.last())
                .and_then(|e| e["test_rmse_mm"].as_f64())
                .unwrap_or(f64::NAN);
            eprintln!(
                "learnt the {} map (6-16-3 logistic) from 4000 practice samples in {:.1} s: test RMSE {rmse:.2} mm",
                tool.name(),
                t.elapsed().as_secs_f64()
            );
            if let Some(f) = &a.save_tool {
                schema.save(f)?;
            }
            schema
        }
    };
    let grip = bodyschema::pmp::tool::attach(&mut s.twin, tool, &schema, &s.q0)?;
    Ok((tool, grip))
}

fn results_csv(
    s: &Setup,
    points: &[String],
    point_idx: &[usize],
    goals: &[Goal],
    results: &[ReachResult],
) -> anyhow::Result<String> {
    let net = &s.twin.body;
    let mut header: Vec<String> = vec!["target".into()];
    for p in points {
        for ax in ["x", "y", "z"] {
            header.push(format!("{p}_target_{ax}_mm"));
        }
    }
    for j in &net.joints {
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
    for (i, (g, r)) in goals.iter().zip(results).enumerate() {
        let truth = s.twin.true_positions(&r.q, point_idx)?;
        let mut row = vec![i.to_string()];
        row.extend(g.targets.iter().flatten().map(|v| format!("{v:.4}")));
        row.extend(r.q.iter().map(|v| format!("{:.5}", v.to_degrees())));
        row.extend(r.reached.iter().map(|v| format!("{v:.4}")));
        for (k, t) in g.targets.iter().enumerate() {
            let d = (0..3)
                .map(|a| (truth[3 * k + a] - t[a]).powi(2))
                .sum::<f64>()
                .sqrt();
            row.push(format!("{d:.4}"));
        }
        row.push(format!("{:.4}", r.residual_mm));
        row.push(
            match r.verdict {
                Verdict::Reached => "reached",
                Verdict::OutOfReach { .. } => "out_of_reach",
            }
            .into(),
        );
        row.push(r.steps.to_string());
        row.push(r.restarts.to_string());
        row.push(format!("{:.1}", r.time_us));
        csv.row(&row);
    }
    Ok(csv.finish())
}

fn print_single(
    s: &Setup,
    points: &[String],
    point_idx: &[usize],
    g: &Goal,
    r: &ReachResult,
) -> anyhow::Result<()> {
    let net = &s.twin.body;
    let truth = s.twin.true_positions(&r.q, point_idx)?;
    match r.verdict {
        Verdict::Reached => println!("reached (body model residual {:.4} mm)", r.residual_mm),
        Verdict::OutOfReach { residual_mm } => {
            println!("out of reach: the body's best is {residual_mm:.2} mm from the goal (model)")
        }
    }
    for (k, p) in points.iter().enumerate() {
        let t = g.targets[k];
        let m = &r.reached[3 * k..3 * k + 3];
        let tr = &truth[3 * k..3 * k + 3];
        let d = (0..3).map(|a| (tr[a] - t[a]).powi(2)).sum::<f64>().sqrt();
        println!(
            "  {p}: target ({:.2}, {:.2}, {:.2}) mm, {} ({:.2}, {:.2}, {:.2}){}",
            t[0],
            t[1],
            t[2],
            if s.learnt { "schema" } else { "reached" },
            m[0],
            m[1],
            m[2],
            if s.learnt {
                format!(
                    ", true ({:.2}, {:.2}, {:.2}): {d:.3} mm from the target",
                    tr[0], tr[1], tr[2]
                )
            } else {
                String::new()
            }
        );
    }
    // Where the network extrapolates, its "reached" is not to be trusted: say so.
    let mut ws = net.workspace();
    net.positions(&mut ws, &r.q)?;
    for (k, b) in &s.known {
        let x = [ws.x[3 * k], ws.x[3 * k + 1], ws.x[3 * k + 2]];
        if !bodyschema::tasks::known::within(b, x) {
            println!(
                "  note: {} ends at ({:.0}, {:.0}, {:.0}) mm, outside the volume its schema was \
                 learnt in ({:?} mm): the schema extrapolates there (reach --plan declines such goals)",
                net.points[*k],
                x[0],
                x[1],
                x[2],
                b.unwrap_or_default()
            );
        }
    }
    println!("  final joints (deg):");
    for (j, v) in net.joints.iter().zip(&r.q) {
        println!("    {j:<18} {:9.3}", v.to_degrees());
    }
    println!(
        "  {} steps, {} imagined restarts, {:.1} µs",
        r.steps, r.restarts, r.time_us
    );
    Ok(())
}

/// The reach a relaxation recorded, as the trajectory file holds it.
pub fn record_of(
    net: &PmpNetwork,
    traj: &Trajectory,
    robot: Option<bodyschema::io::trajectory::RobotSource>,
    knowledge: Option<String>,
    targets: &[(String, [f64; 3])],
) -> bodyschema::io::trajectory::TrajectoryFile {
    bodyschema::io::trajectory::TrajectoryFile::of_relaxation(net, traj, robot, knowledge, targets)
}

/// How a trajectory file names the robot the command line chose (the iCub by default).
pub fn robot_source(
    r: &super::robot::RobotArgs,
) -> Option<bodyschema::io::trajectory::RobotSource> {
    use bodyschema::io::trajectory::RobotSource;
    match (&r.robot, &r.urdf) {
        (_, Some(file)) => Some(RobotSource::Urdf {
            urdf: file.display().to_string(),
            base: r.base.clone().unwrap_or_default(),
            tips: r.tip.clone(),
        }),
        (Some(name), None) => Some(RobotSource::Builtin {
            builtin: name.clone(),
        }),
        (None, None) => Some(RobotSource::Builtin {
            builtin: "icub".into(),
        }),
    }
}

/// Writes a recorded reach as `.json` (the trajectory file) or `.csv`.
pub fn write_trajectory(
    path: &Path,
    net: &PmpNetwork,
    traj: &Trajectory,
    record: &bodyschema::io::trajectory::TrajectoryFile,
) -> anyhow::Result<()> {
    match path.extension().and_then(|e| e.to_str()).unwrap_or("") {
        "json" => record.write(path)?,
        "csv" => {
            bodyschema::io::write_atomic(path, reach_tables::trajectory_csv(net, traj).as_bytes())?
        }
        other => bail!(
            "--trajectory {}: extension '{other}' is not csv or json",
            path.display()
        ),
    }
    Ok(())
}

/// `reach --plan`: which means reaches the target, imagined.
fn plan(a: &Args, stick_mm: f64) -> anyhow::Result<()> {
    use bodyschema::tasks::planner::ReachPlanner;
    let super::robot::Body {
        model,
        is_icub,
        knowledge,
        ..
    } = super::robot::body(&a.robot, a.schema.as_deref(), a.exact)?;
    if !is_icub {
        bail!("--plan chooses among the iCub's arms, torso and a stick; this robot has one chain");
    }
    if !(stick_mm.is_finite() && stick_mm >= 0.0) {
        bail!("--plan {stick_mm}: the stick length must be 0 (no stick) or a length in mm");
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
