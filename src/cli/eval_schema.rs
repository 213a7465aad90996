use std::path::PathBuf;

use bodyschema::babble::Aabb;
use bodyschema::schema::Schema;
use bodyschema::schema::eval::evaluate;

use super::robot::RobotArgs;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Schema file (safetensors).
    #[arg(long)]
    pub schema: PathBuf,
    /// Robot and chain to check against (default: those the schema was learnt on).
    #[command(flatten)]
    pub robot: RobotArgs,
    /// Fresh postures drawn uniformly in the joint limits.
    #[arg(long, default_value_t = 20_000)]
    pub samples: usize,
    #[arg(long, default_value_t = 1_000_003)]
    pub seed: u64,
    /// Evaluate inside this box (mm); default: the box the schema's training data was babbled in.
    #[command(flatten)]
    pub workspace: super::babble::BoxArgs,
    /// Evaluate over the whole joint range, even if the schema was learnt in a box.
    #[arg(long, conflicts_with = "box_mm")]
    pub whole_range: bool,
    #[arg(long)]
    pub json: bool,
    /// Score against a real body (a TOML of the description and its deviations) as a camera
    /// sees it, over the whole joint range, beside the description's own error.
    #[arg(long, value_name = "BODY.toml")]
    pub real: Option<PathBuf>,
    /// The camera of --real (its pose error; noise and outliers are left out of the truth).
    #[arg(long, value_name = "CAMERA.toml", requires = "real")]
    pub camera: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.samples == 0 {
        anyhow::bail!("--samples must be at least 1");
    }
    let schema = Schema::load(&a.schema)?;
    if let Some(real) = &a.real {
        use bodyschema::observe::{
            camera::Camera, evaluate, evaluate_nominal, real_body::RealBody,
        };
        let body = RealBody::load(real)?;
        schema.check_chain(&body.nominal)?;
        let camera = match &a.camera {
            Some(f) => Camera::load(f)?,
            None => Camera::perfect(),
        };
        let s = evaluate(&schema, &body, &camera, a.samples, a.seed)?;
        let nominal = evaluate_nominal(&body, &camera, a.samples, a.seed)?;
        if a.json {
            println!(
                "{}",
                serde_json::to_string_pretty(
                    &serde_json::json!({"schema": s, "description": nominal})
                )?
            );
        } else {
            println!(
                "{} against the real body {}{}, {} fresh readings over the whole joint range (seed {}):",
                a.schema.display(),
                real.display(),
                a.camera
                    .as_ref()
                    .map_or(String::new(), |c| format!(" seen by {}", c.display())),
                s.samples,
                a.seed
            );
            println!(
                "  schema      RMSE {:.4} mm, max {:.3} mm\n  description RMSE {:.4} mm, max {:.3} mm",
                s.rmse_mm, s.max_mm, nominal.rmse_mm, nominal.max_mm
            );
            if let Some(p) = schema.posterior()? {
                let coverage = bodyschema::observe::band_coverage(
                    &p,
                    &body,
                    &camera,
                    a.samples.min(5000),
                    a.seed,
                )?;
                println!(
                    "  its own 95 % band holds {:.1} % of the true errors",
                    100.0 * coverage
                );
            }
        }
        if !a.json {
            sureness(&schema, &body.nominal, a.samples, a.seed)?;
        }
        return Ok(());
    }
    let chain = super::train::chain_of(&schema, &a.schema, &a.robot)?;
    let trained_in: Option<Aabb> = schema.meta.training.workspace_box_m();
    let workspace = match (a.workspace.aabb()?, a.whole_range) {
        (Some(b), _) => Some(b),
        (None, true) => None,
        (None, false) => trained_in,
    };
    let s = evaluate(&schema, &chain, a.samples, a.seed, workspace)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!(
            "{} on {} / {}, {} fresh samples (seed {}) {}, error against the true kinematics:",
            a.schema.display(),
            chain.model().name,
            chain.name(),
            s.samples,
            a.seed,
            match workspace {
                Some(b) => format!(
                    "in the box x [{:.0}, {:.0}] y [{:.0}, {:.0}] z [{:.0}, {:.0}] mm",
                    b.min[0] * 1e3,
                    b.max[0] * 1e3,
                    b.min[1] * 1e3,
                    b.max[1] * 1e3,
                    b.min[2] * 1e3,
                    b.max[2] * 1e3
                ),
                None => "over the whole joint range".to_string(),
            }
        );
        println!(
            "  RMSE {:.4} mm (per coordinate {:.4} mm), mean {:.4} mm, std {:.4} mm, max {:.3} mm",
            s.rmse_mm, s.rmse_per_coordinate_mm, s.mean_mm, s.std_mm, s.max_mm
        );
        println!(
            "  per axis RMSE x {:.4} y {:.4} z {:.4} mm; std x {:.4} y {:.4} z {:.4} mm",
            s.axis_rmse_mm[0],
            s.axis_rmse_mm[1],
            s.axis_rmse_mm[2],
            s.axis_std_mm[0],
            s.axis_std_mm[1],
            s.axis_std_mm[2]
        );
        sureness(&schema, &chain, a.samples, a.seed)?;
    }
    Ok(())
}

/// What a chain schema's posterior says of itself over fresh whole-range readings: the error it
/// expects, the noise it was learnt with, what its looks left unidentified.
fn sureness(
    schema: &Schema,
    chain: &bodyschema::kinematics::Chain,
    samples: usize,
    seed: u64,
) -> anyhow::Result<()> {
    let Some(p) = schema.posterior()? else {
        return Ok(());
    };
    let q = bodyschema::babble::babble(
        chain,
        &bodyschema::babble::BabbleParams {
            samples: samples.min(5000),
            seed,
            ..Default::default()
        },
    )?
    .q;
    let (expected, unidentified) = p.expected_rmse_mm(&q)?;
    let o = p.observability();
    println!(
        "  the schema expects RMSE {expected:.4} mm over the whole range{} (its posterior: {} looks, noise {:.3} mm per axis, {} of {} numbers identified)",
        if unidentified {
            " where identified"
        } else {
            ""
        },
        p.looks(),
        p.noise_m() * 1e3,
        o.rank,
        o.numbers
    );
    for u in &o.unidentified {
        println!("  unidentified: {u}");
    }
    Ok(())
}
