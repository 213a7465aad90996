//! `bodyschema task`: run the fuse-box assembly on a scene, once or over random layouts.

use std::path::PathBuf;

use bodyschema::observe::{camera::Camera, evaluate_in, real_body::RealBody};
use bodyschema::report::ReportDir;
use bodyschema::schema::Schema;
use bodyschema::tasks::assembly::{self, Workcell};
use bodyschema::tasks::on_real_body::{self, Knower, MidRun};
use bodyschema::tasks::scene::Scene;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A scene file (TOML, bodyschema-scene/1) or a built-in scene (icub-fuse-box,
    /// staubli-fuse-box).
    #[arg(default_value = "icub-fuse-box")]
    pub scene: String,
    /// Trials: more than one draws random layouts from the scene's [layouts] ranges.
    #[arg(long, default_value_t = 1)]
    pub trials: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The schema (default: the shipped one for the scene's robot: the iCub's right arm + torso,
    /// the TX90L links schema).
    #[arg(long, value_name = "FILE")]
    pub schema: Option<PathBuf>,
    /// Output folder (default reports/task-<scene>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Imagine only: decide the plan on the body schema from one look (reach above the fuse,
    /// the push and the left hand for it, the path over the box) and print it; nothing moves.
    #[arg(long)]
    pub imagine: bool,
    /// Also measure success against perception noise: these noise levels (mm, comma
    /// separated), --trials random layouts each.
    #[arg(long, value_delimiter = ',', value_name = "MM")]
    pub noise_curve: Vec<f64>,
    /// Write the scene (TOML) to this file and exit: a starting point for your own.
    #[arg(long, value_name = "FILE")]
    pub write_scene: Option<PathBuf>,
    /// Run on a body that is not its description (a real-body TOML, as in examples/real/), seen
    /// by --camera. The schema is learnt from 2,000 of the camera's observations first (or is
    /// --schema, learnt from what that camera saw).
    #[arg(long, value_name = "FILE", requires = "camera", conflicts_with_all = ["imagine", "noise_curve"])]
    pub real: Option<PathBuf>,
    /// The camera that sees the real body (a camera TOML, as in examples/real/).
    #[arg(long, value_name = "FILE", requires = "real")]
    pub camera: Option<PathBuf>,
    /// With --real: follow the body online, every look at the arm updating its schema.
    #[arg(long, requires = "real")]
    pub follow: bool,
    /// Also write a 3D view of the run (one self-contained HTML page): the robots replaying
    /// every step, the scene, the hand paths and, for two arms, their closest approach. One
    /// trial only.
    #[arg(long, value_name = "FILE.html")]
    pub view: Option<PathBuf>,
    /// With --real: a change that strikes before trial N: grasp:X,Y,Z@N (mm, the hand's
    /// frame), bend:JOINT:AX,AY,AZ:DEG@N or slip:JOINT:DEG@N (0-based chain joints).
    #[arg(long, value_name = "CHANGE", requires = "real")]
    pub change: Option<String>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let scene = load_scene(&a.scene)?;
    if let Some(f) = &a.write_scene {
        bodyschema::io::write_atomic(f, scene.to_toml().as_bytes())?;
        eprintln!("scene: {}", f.display());
        return Ok(());
    }
    check(&a, &scene)?;
    let schema = a.schema.as_ref().map(|f| Schema::load(f)).transpose()?;
    if let Some(real) = &a.real {
        return run_real(&a, &scene, real, schema);
    }
    let t = std::time::Instant::now();
    let cell = Workcell::for_scene(&scene, schema.as_ref())?;
    if a.imagine {
        return imagine(&a, &scene, &cell);
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("reports").join(format!("task-{}", scene.name)));
    let dir = ReportDir::create(&out)?;
    let pb = indicatif::ProgressBar::new(a.trials as u64);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} trial {pos}/{len} [{elapsed} elapsed, ~{eta} left]",
        )
        .expect("template"),
    );
    if a.trials == 1 {
        pb.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let s = super::report::assembly(
        &scene,
        &cell,
        a.trials,
        a.seed,
        &dir,
        &super::command_line(),
        &|| pb.inc(1),
    )?;
    pb.finish_and_clear();
    print_summary(&s, &scene, t.elapsed().as_secs_f64());
    if let Some(file) = &a.view {
        // The one trial again (run_trials' seed for trial 0): the report keeps no motions.
        let o = cell.run(&scene, a.seed * 7, &cell.params())?;
        let title = format!("bodyschema task {}", scene.name);
        bodyschema::view::assembly::view(&scene, &cell, &o, &title)?.write_html(file)?;
        println!("view: {}", file.display());
    }
    if !a.noise_curve.is_empty() {
        let rows = super::report::assembly_noise_curve(
            &scene,
            &cell,
            &a.noise_curve,
            a.trials,
            a.seed,
            &dir,
            &super::command_line(),
        )?;
        for r in rows {
            println!(
                "  noise {} mm: pick {:.1} %, insertion {:.1} %, overall {:.1} %",
                r.noise_mm,
                100.0 * r.pick,
                100.0 * r.insertion,
                100.0 * r.overall
            );
        }
    }
    println!("wrote {}", dir.dir.display());
    Ok(())
}

/// A scene file (TOML) or a built-in scene.
fn load_scene(name: &str) -> anyhow::Result<Scene> {
    let path = PathBuf::from(name);
    Ok(
        if path.extension().is_some_and(|e| e == "toml") || path.exists() {
            Scene::load(&path)?
        } else {
            Scene::builtin(name)?
        },
    )
}

/// The flags checked before anything runs: the trial count, each noise level, and what
/// `--view` cannot draw.
fn check(a: &Args, scene: &Scene) -> anyhow::Result<()> {
    if a.trials == 0 {
        anyhow::bail!("--trials must be at least 1");
    }
    // Each trial's record (about 9 KB) is held for the report and its tables.
    const MAX_TRIALS: usize = 100_000;
    if a.trials > MAX_TRIALS {
        anyhow::bail!(
            "--trials {}: at most {MAX_TRIALS} (each trial's record, about 9 KB, is held for the \
             report; {} would take about {:.0} GB)",
            a.trials,
            a.trials,
            a.trials as f64 * 9e3 / 1e9
        );
    }
    // Checked before the main trials run, not after.
    for v in &a.noise_curve {
        let mut p = scene.perception;
        p.noise_mm = *v;
        p.validate()
            .map_err(|e| anyhow::anyhow!("--noise-curve {}: {e}", bodyschema::io::shown(*v)))?;
    }
    if a.view.is_none() {
        return Ok(());
    }
    let clash = if a.trials > 1 {
        Some(format!("--trials {}", a.trials))
    } else if a.imagine {
        Some("--imagine (nothing moves)".into())
    } else if !a.noise_curve.is_empty() {
        Some("--noise-curve".into())
    } else if a.real.is_some() {
        Some("--real".into())
    } else {
        None
    };
    match clash {
        Some(c) => anyhow::bail!("--view draws one trial of the scene's own robots; not with {c}"),
        None => Ok(()),
    }
}

/// The assembly's rates, imagination's agreement, the arms' clearance and the failures.
fn print_summary(
    s: &bodyschema::tasks::experiments::assembly::AssemblySummary,
    scene: &Scene,
    took_s: f64,
) {
    println!(
        "{}: {} trial(s) in {:.1} s: pick {:.1} %, insertion {:.1} %, overall {:.1} % (box pushed in {:.1} %); \
         perception bias {} mm, noise {} mm",
        s.scene,
        s.trials,
        took_s,
        100.0 * s.pick,
        100.0 * s.insertion,
        100.0 * s.overall,
        100.0 * s.pushed,
        scene.perception.bias_mm,
        scene.perception.noise_mm
    );
    println!(
        "  imagination predicted success in {:.1} % and agreed with the outcome in {:.1} %",
        100.0 * s.predicted,
        100.0 * s.agreement
    );
    if s.torso_recruited > 0.0 {
        println!(
            "  the left arm recruited the torso for its push in {:.1} %",
            100.0 * s.torso_recruited
        );
    }
    if let Some(arms) = &s.arms {
        println!(
            "  arms: {} collision(s) executed; smallest clearance {:.1} mm executed, {:.1} mm \
             imagined (safety {:.1} mm); schedules {}",
            arms.collisions,
            arms.min_executed_mm,
            arms.min_predicted_mm,
            arms.safety_mm,
            arms.schedules
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    for (k, c) in &s.failures {
        println!("  failed: {k}: {c}");
    }
}

/// The assembly on a real body, learnt from the camera (or `schema`), kept or followed.
fn run_real(
    a: &Args,
    scene: &Scene,
    real: &std::path::Path,
    schema: Option<Schema>,
) -> anyhow::Result<()> {
    let t = std::time::Instant::now();
    let body = RealBody::load(real)?;
    let camera = Camera::load(a.camera.as_deref().expect("clap: --real requires --camera"))?;
    let change: Option<MidRun> = a.change.as_deref().map(str::parse).transpose()?;
    let mut after = body.clone();
    if let Some(c) = &change {
        if c.at >= a.trials {
            anyhow::bail!(
                "--change strikes before trial {}, but only {} trial(s) run",
                c.at,
                a.trials
            );
        }
        c.change.apply(&mut after)?;
    }
    let pair = scene.pusher.is_some();
    // The two-arm cell works where the shipped links schema was babbled.
    let ranges = pair.then(on_real_body::pair_cell_ranges).transpose()?;
    let mut knower = knower_of(a, &body, &camera, schema, 1, &ranges)?;
    let pusher_camera = if pair {
        Some(on_real_body::camera_of_pusher(&camera, scene)?)
    } else {
        None
    };
    let mut pusher = match &pusher_camera {
        Some(c) => Some(knower_of(a, &body, c, None, 2, &ranges)?),
        None => None,
    };
    let trials = on_real_body::AssemblyTrials {
        body: &body,
        camera: &camera,
        scene,
        trials: a.trials,
        change: change.as_ref(),
        seed: a.seed,
    };
    let runs = match (&mut pusher, &ranges) {
        (Some(p), Some(r)) => on_real_body::pair_assembly_run(&trials, &mut knower, p, r)?,
        _ => on_real_body::icub_assembly_run(&trials, &mut knower)?,
    };
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("reports").join(format!("task-{}-real", scene.name)));
    let file = write_real_trials(&out, &runs)?;
    print_real(
        scene,
        real,
        &knower,
        &runs,
        change.as_ref(),
        t.elapsed().as_secs_f64(),
    );
    // Each schema at the end against the body as it then is.
    let arms = std::iter::once(("schema", &knower, &camera)).chain(
        pusher
            .as_ref()
            .zip(pusher_camera.as_ref())
            .map(|(p, c)| ("pusher's schema", p, c)),
    );
    for (label, k, cam) in arms {
        if let bodyschema::pmp::preset::Knowledge::Schema(s) = k.knowledge() {
            let e = evaluate_in(&s, &after, cam, 2000, 9, ranges.clone())?;
            let looks = match k {
                Knower::Adapted {
                    accepted, rejected, ..
                } => format!("; it took {accepted} looks and turned down {rejected}"),
                _ => String::new(),
            };
            println!(
                "  {label} at the end: {:.3} mm RMSE against the body as it then is (max {:.2} mm){looks}",
                e.rmse_mm, e.max_mm
            );
        }
    }
    println!("wrote {}", file.display());
    Ok(())
}

/// What drives an arm of the real body: `given` (a chain schema), else a schema learnt from
/// 2,000 of `cam`'s observations; kept as learnt, or followed online with `--follow`.
fn knower_of(
    a: &Args,
    body: &RealBody,
    cam: &Camera,
    given: Option<Schema>,
    seed: u64,
    ranges: &Option<Vec<bodyschema::kinematics::Limits>>,
) -> anyhow::Result<Knower> {
    let (learnt, adapter) = match given {
        Some(s) => {
            let bodyschema::schema::SchemaMap::Chain(c) = s.map.clone() else {
                anyhow::bail!(
                    "--real drives the body with a kinematic-chain schema, not {}",
                    s.summary()
                );
            };
            let ad = bodyschema::schema::adapt::ChainAdapter::new(
                c,
                bodyschema::schema::adapt::AdaptParams::default(),
            )?;
            (s, ad)
        }
        None => {
            eprintln!("learning the schema from 2,000 of the camera's observations ...");
            on_real_body::learn_seen(body, cam, 2000, seed, ranges.clone())?
        }
    };
    Ok(if a.follow {
        Knower::adapted(learnt, adapter)?
    } else {
        Knower::Learnt(Box::new(learnt))
    })
}

/// Each real trial's outcome, as `real_trials.csv` in `out`.
fn write_real_trials(
    out: &std::path::Path,
    runs: &[assembly::AssemblyOutcome],
) -> anyhow::Result<PathBuf> {
    let mut csv = bodyschema::report::Csv::new(&[
        "trial",
        "pick",
        "insertion",
        "insertion_error_mm",
        "failure",
    ]);
    for (i, o) in runs.iter().enumerate() {
        csv.row(&[
            i.to_string(),
            u8::from(o.pick).to_string(),
            u8::from(o.insertion).to_string(),
            o.insertion_error_mm.to_string(),
            o.failure.as_ref().map_or(String::new(), |f| f.to_string()),
        ]);
    }
    let dir = ReportDir::create(out)?;
    Ok(dir.write("real_trials.csv", &csv.finish())?)
}

/// The real trials' success, before and after a change where one struck.
fn print_real(
    scene: &Scene,
    real: &std::path::Path,
    knower: &Knower,
    runs: &[assembly::AssemblyOutcome],
    change: Option<&MidRun>,
    took_s: f64,
) {
    let ok = |o: &assembly::AssemblyOutcome| o.pick && o.insertion;
    let rate = |r: &[assembly::AssemblyOutcome]| {
        100.0 * r.iter().filter(|o| ok(o)).count() as f64 / r.len().max(1) as f64
    };
    let way = knower.name();
    match change {
        Some(c) => println!(
            "{} on {} ({way}): {} trial(s) in {:.1} s: success {:.1} % before the change, {:.1} % after it ({:?} before trial {})",
            scene.name,
            real.display(),
            runs.len(),
            took_s,
            rate(&runs[..c.at]),
            rate(&runs[c.at..]),
            c.change,
            c.at
        ),
        None => println!(
            "{} on {} ({way}): {} trial(s) in {:.1} s: success {:.1} %",
            scene.name,
            real.display(),
            runs.len(),
            took_s,
            rate(runs)
        ),
    }
}

fn imagine(a: &Args, scene: &Scene, cell: &Workcell) -> anyhow::Result<()> {
    let p = cell.params();
    let random = a.trials > 1 && scene.layouts.is_some();
    let mut feasible = 0;
    for i in 0..a.trials {
        let s = if random {
            assembly::random_layout(scene, a.seed * 10_007 + i as u64)?
        } else {
            scene.clone()
        };
        let plan = cell.imagine_plan(&s, a.seed * 7 + i as u64, &p)?;
        feasible += plan.feasible as usize;
        if i < 5 {
            println!(
                "trial {i}: fuse ({:.0}, {:.0}), box ({:.0}, {:.0}) mm: pick {}, push {}, {}, path {} => {}",
                s.fuse.position_mm[0],
                s.fuse.position_mm[1],
                s.fuse_box.position_mm[0],
                s.fuse_box.position_mm[1],
                if plan.pick_reachable {
                    "reachable"
                } else {
                    "out of reach"
                },
                match plan.push_mm {
                    Some(0.0) => "not needed".to_string(),
                    Some(v) => format!("{v:.0} mm"),
                    None => "none brings the box into reach".to_string(),
                },
                if plan.push_mm == Some(0.0) {
                    "nothing to push"
                } else if plan.push_reachable {
                    "the other arm can push"
                } else {
                    "the other arm cannot push"
                },
                match plan.bump_mm {
                    Some(0.0) => "straight".to_string(),
                    Some(h) => format!("bump {h:.0} mm"),
                    None => "none".to_string(),
                },
                if plan.feasible {
                    "feasible"
                } else {
                    "not feasible"
                }
            );
        }
    }
    println!(
        "{}: imagination finds {} of {} trial(s) feasible ({:.1} %); nothing moved",
        scene.name,
        feasible,
        a.trials,
        100.0 * feasible as f64 / a.trials as f64
    );
    Ok(())
}
