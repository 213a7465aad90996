use std::path::PathBuf;

use anyhow::Context;
use bodyschema::babble::Dataset;
use bodyschema::observe::{Observed, replay, truth_sidecar};
use bodyschema::schema::adapt::{AdaptParams, ChainAdapter};
use bodyschema::schema::{Schema, SchemaMap};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The kinematic-chain schema to follow the body from.
    #[arg(long)]
    pub schema: PathBuf,
    /// Observations to replay in order (joint readings and seen positions, the layout of
    /// `babble`); with FILE.truth.csv beside it, each prediction is scored against the truth.
    #[arg(long, value_name = "CSV")]
    pub data: PathBuf,
    /// The adapted schema.
    #[arg(long, short)]
    pub out: PathBuf,
    /// The error over time (one row per observation).
    #[arg(long, value_name = "CSV")]
    pub errors: Option<PathBuf>,
    /// Noise per axis of the seen positions (mm).
    #[arg(long, default_value_t = 2.0)]
    pub noise_mm: f64,
    /// Prior spread of the schema's numbers (mm), without --fit-data.
    #[arg(long, default_value_t = 0.1)]
    pub prior_mm: f64,
    /// The observations the schema was learnt from: its prior is then that fit's posterior
    /// (tighter where the data pinned it down, which keeps what it knows).
    #[arg(long, value_name = "CSV")]
    pub fit_data: Option<PathBuf>,
    /// Forgetting factor in (0.5, 1].
    #[arg(long, default_value_t = 0.998)]
    pub forgetting: f64,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let schema = Schema::load(&a.schema)?;
    let chain = schema
        .chain_schema()
        .with_context(|| format!("--schema {}", a.schema.display()))?
        .clone();
    let data = Dataset::read(&a.data)?;
    if data.meta.joints != schema.meta.joints || data.meta.points != schema.points() {
        anyhow::bail!(
            "{}: joints [{}] and points [{}] are not the schema's [{}] and [{}]",
            a.data.display(),
            data.meta.joints.join(", "),
            data.meta.points.join(", "),
            schema.meta.joints.join(", "),
            schema.points().join(", ")
        );
    }
    let truth = if truth_sidecar(&a.data).exists() {
        Some(Observed::read_truth(&a.data, data.meta.points.len())?.0)
    } else {
        None
    };
    let params = AdaptParams {
        noise_mm: a.noise_mm,
        prior_mm: a.prior_mm,
        forgetting: a.forgetting,
        ..AdaptParams::default()
    };
    let mut adapter = match &a.fit_data {
        Some(f) => {
            let fit = Dataset::read(f)?;
            if fit.meta.joints != data.meta.joints || fit.meta.points != data.meta.points {
                anyhow::bail!(
                    "--fit-data {}: its joints and points are not those of --data",
                    f.display()
                );
            }
            ChainAdapter::after_fit(chain, params.clone(), &fit.q, &fit.x)?
        }
        None => ChainAdapter::new(chain, params.clone())?,
    };
    let rows = replay(&mut adapter, &data, truth.as_deref())?;
    let mut adapted = schema.clone();
    adapted.map = SchemaMap::Chain(adapter.schema().clone());
    adapted.meta.training.record(
        "adapted",
        serde_json::json!({
            "from": a.schema.display().to_string(),
            "observations": a.data.display().to_string(),
            "params": params,
            "command": super::command_line(),
        }),
    );
    adapted.save(&a.out)?;
    if let Some(path) = &a.errors {
        let mut text = String::from(
            "observation,innovation_mm,sigmas,accepted,change,kept,error_mm,update_us\n",
        );
        for (i, r) in rows.iter().enumerate() {
            text.push_str(&format!(
                "{i},{:.4},{:.3},{},{},{},{},{:.1}\n",
                r.step.innovation_mm,
                r.step.sigmas,
                r.step.accepted as u8,
                r.step.change as u8,
                r.step.kept.map_or(String::new(), |k| k.to_string()),
                r.error_mm.map_or(String::new(), |e| format!("{e:.4}")),
                r.update_us
            ));
        }
        bodyschema::io::write_atomic(path, text.as_bytes())?;
    }
    let rejected = rows.iter().filter(|r| !r.step.accepted).count();
    let changes = rows.iter().filter(|r| r.step.change).count();
    let mean_us = rows.iter().map(|r| r.update_us).sum::<f64>() / rows.len().max(1) as f64;
    let last: Vec<f64> = rows
        .iter()
        .rev()
        .take(50)
        .filter_map(|r| r.error_mm)
        .collect();
    println!(
        "{}: {} observations followed ({rejected} rejected, {changes} changes), {mean_us:.1} µs per update{}",
        a.out.display(),
        rows.len(),
        if last.is_empty() {
            String::new()
        } else {
            format!(
                "; RMSE against the truth over the last {}: {:.4} mm",
                last.len(),
                (last.iter().map(|e| e * e).sum::<f64>() / last.len() as f64).sqrt()
            )
        }
    );
    Ok(())
}
