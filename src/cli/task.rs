//! `bodyschema task`: run the fuse-box assembly on a scene, once or over random layouts.

use std::path::PathBuf;

use bodyschema::report::ReportDir;
use bodyschema::report::act_tables;
use bodyschema::schema::Schema;
use bodyschema::tasks::assembly::{self, Workcell};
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
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let path = PathBuf::from(&a.scene);
    let scene = if path.extension().is_some_and(|e| e == "toml") || path.exists() {
        Scene::load(&path)?
    } else {
        Scene::builtin(&a.scene)?
    };
    if let Some(f) = &a.write_scene {
        bodyschema::io::write_atomic(f, scene.to_toml().as_bytes())?;
        eprintln!("scene: {}", f.display());
        return Ok(());
    }
    if a.trials == 0 {
        anyhow::bail!("--trials must be at least 1");
    }
    let schema = a.schema.as_ref().map(|f| Schema::load(f)).transpose()?;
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
    let s = act_tables::assembly_report(
        &scene,
        &cell,
        a.trials,
        a.seed,
        &dir,
        &super::command_line(),
    )?;
    println!(
        "{}: {} trial(s) in {:.1} s: pick {:.1} %, insertion {:.1} %, overall {:.1} % (box pushed in {:.1} %); \
         perception bias {} mm, noise {} mm",
        s.scene,
        s.trials,
        t.elapsed().as_secs_f64(),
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
    if !a.noise_curve.is_empty() {
        let rows = act_tables::assembly_noise_curve(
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
