//! The kinematic-chain schema's figures ([`crate::tasks::experiments::chain`]): noiseless fits
//! of six robots, the share of seeds whose automatic restarts find the global fit, and the
//! error against the number of noisy samples, as Markdown, CSV and SVG.

use super::{Csv, ReportDir, plot};
use crate::error::Result;
use crate::tasks::experiments::chain::{ChainReportConfig, ChainResults, Fit, GLOBAL_MM};

fn csv_row(csv: &mut Csv, name: &str, seed: u64, samples: usize, noise: String, r: &Fit) {
    csv.row(&[
        name.to_string(),
        seed.to_string(),
        samples.to_string(),
        noise,
        format!("{:e}", r.0),
        format!("{:.3}", r.1),
        r.2.to_string(),
    ]);
}

/// The noiseless table.
fn noiseless(cfg: &ChainReportConfig, r: &ChainResults, md: &mut String, csv: &mut Csv) {
    md.push_str(&format!(
        "## Noiseless, {} samples, {} seeds per robot\n\n\
         | robot | DoF | RMSE seed 1 (mm) | wall seed 1 (s) | global fits | worst RMSE (mm) | median wall (s) | max wall (s) | median starts |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        cfg.samples, cfg.seeds
    ));
    for f in &r.robots {
        let (name, runs) = (&f.name, &f.noiseless);
        for (seed, r) in (1..).zip(runs) {
            csv_row(csv, name, seed, cfg.samples, "0".into(), r);
        }
        let global = runs.iter().filter(|r| r.0 <= GLOBAL_MM).count();
        let worst = runs.iter().map(|r| r.0).fold(0.0, f64::max);
        let mut walls: Vec<f64> = runs.iter().map(|r| r.1).collect();
        walls.sort_by(f64::total_cmp);
        let mut starts: Vec<usize> = runs.iter().map(|r| r.2).collect();
        starts.sort();
        md.push_str(&format!(
            "| {name} | {} | {:.1e} | {:.2} | {global} / {} | {:.1e} | {:.2} | {:.2} | {} |\n",
            f.dof,
            runs[0].0,
            runs[0].1,
            runs.len(),
            worst,
            walls[walls.len() / 2],
            walls[walls.len() - 1],
            starts[starts.len() / 2],
        ));
    }
}

/// Writes chain_schema.{md,csv} and noise_curve.svg into `dir`.
pub fn write_chain(
    cfg: &ChainReportConfig,
    r: &ChainResults,
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    let mut md = format!(
        "# The kinematic-chain schema: any body, learnt in seconds, valid everywhere\n\n\
         Regenerate: `{command}`\n\n\
         Each fit babbles the chain uniformly in its joint limits (seeded), learns a chain schema \
         with the automatic restarts (`ChainFitParams::default()`: random starts screened on 300 \
         samples until one fits exactly or, after at least 16, two agree; the best polished on all \
         the data) and is scored against the TRUE body on {} fresh postures over the whole joint \
         range. Wall times include babbling and all the starts, on {} threads of this \
         machine. A fit is global when its error is at most {GLOBAL_MM} mm.\n\n",
        cfg.eval_samples, r.threads
    );
    let mut csv = Csv::new(&[
        "robot", "seed", "samples", "noise_mm", "rmse_mm", "wall_s", "starts",
    ]);
    noiseless(cfg, r, &mut md, &mut csv);
    md.push_str(&format!(
        "\n## {} mm Gaussian noise per axis: error against the number of samples\n\n\
         Mean (and worst) whole-range RMSE against the true body over {} seeds.\n\n| robot |",
        cfg.noise_mm, cfg.noise_seeds
    ));
    for n in &cfg.noise_sizes {
        md.push_str(&format!(" {n} |"));
    }
    md.push_str("\n|---|");
    md.push_str(&"---|".repeat(cfg.noise_sizes.len()));
    md.push('\n');
    let mut series = Vec::new();
    for f in &r.robots {
        md.push_str(&format!("| {} |", f.name));
        let mut pts = Vec::new();
        for (n, errs) in &f.noisy {
            for (seed, r) in (1..).zip(errs) {
                csv_row(&mut csv, &f.name, seed, *n, cfg.noise_mm.to_string(), r);
            }
            let mean = errs.iter().map(|r| r.0).sum::<f64>() / errs.len() as f64;
            let worst = errs.iter().map(|r| r.0).fold(0.0, f64::max);
            let wall = errs.iter().map(|r| r.1).sum::<f64>() / errs.len() as f64;
            md.push_str(&format!(" {mean:.3} ({worst:.3}; {wall:.1} s) |"));
            pts.push((*n as f64, mean));
        }
        md.push('\n');
        series.push((f.name.clone(), pts));
    }
    md.push_str(
        "\nCells: mean RMSE in mm (worst seed; mean wall time of a fit). ![error against samples](noise_curve.svg)\n",
    );
    let named: Vec<(&str, Vec<(f64, f64)>)> = series
        .iter()
        .map(|(n, p)| (n.as_str(), p.iter().map(|(x, y)| (x.log10(), *y)).collect()))
        .collect();
    plot::lines(
        &dir.path("noise_curve.svg"),
        &format!(
            "Chain schema, {} mm noise per axis: whole-range RMSE vs samples",
            cfg.noise_mm
        ),
        "log10(samples)",
        "RMSE against the true body (mm)",
        &named,
        true,
    )?;
    dir.write("chain_schema.csv", &csv.finish())?;
    dir.write("chain_schema.md", &md)?;
    Ok(())
}
