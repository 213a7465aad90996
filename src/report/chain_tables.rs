//! The kinematic-chain schema's figures: noiseless fits of six robots, the share of
//! seeds whose automatic restarts find the global fit, and the error against the number of
//! noisy samples. Every error is against the true body on fresh postures over the whole joint
//! range.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use super::{Csv, ReportDir, plot};
use crate::babble::{BabbleParams, babble};
use crate::error::Result;
use crate::kinematics::{Chain, builtin, urdf};
use crate::schema::chain_fit::ChainFitParams;
use crate::schema::eval::evaluate;
use crate::schema::fit::fit_chain_schema;

/// A fit is the global one when its whole-range error is at most this (mm).
const GLOBAL_MM: f64 = 0.01;

/// What the report runs.
#[derive(Debug, Clone)]
pub struct ChainReportConfig {
    /// Noiseless samples per fit.
    pub samples: usize,
    /// Seeds per robot for the share of global fits.
    pub seeds: u64,
    /// Sample counts of the noise curve.
    pub noise_sizes: Vec<usize>,
    /// Gaussian noise per axis on the seen positions (mm).
    pub noise_mm: f64,
    /// Seeds per point of the noise curve.
    pub noise_seeds: u64,
    /// Fresh whole-range postures each schema is scored on.
    pub eval_samples: usize,
    /// The folder holding the UR5, Panda and iiwa URDF fixtures.
    pub fixtures: std::path::PathBuf,
}

impl Default for ChainReportConfig {
    fn default() -> Self {
        ChainReportConfig {
            samples: 2000,
            seeds: 20,
            noise_sizes: vec![200, 500, 1000, 2000, 5000, 20000],
            noise_mm: 2.0,
            noise_seeds: 3,
            eval_samples: 20_000,
            fixtures: "tests/fixtures/urdf".into(),
        }
    }
}

impl ChainReportConfig {
    /// Small sizes, to check the pipeline in seconds.
    pub fn quick(mut self) -> Self {
        self.seeds = 2;
        self.noise_sizes = vec![200, 1000];
        self.noise_seeds = 1;
        self.eval_samples = 2000;
        self
    }
}

/// The robots of the report: name, and the chain of its main effector point.
pub fn robots(fixtures: &Path) -> Result<Vec<(String, Chain)>> {
    let builtin_chain = |robot: &str, chain: &str, point: &str| -> Result<(String, Chain)> {
        let c = Chain::named(builtin::load(robot)?, chain)?.with_points(&[point])?;
        Ok((format!("{robot} / {chain}"), c))
    };
    let urdf_chain = |file: &str, base: &str, tip: &str| -> Result<(String, Chain)> {
        let path = fixtures.join(file);
        let model = Arc::new(urdf::load_file(&path, base, &[tip])?);
        let name = model.chains[0].name.clone();
        Ok((
            format!("{file} {base} → {tip}"),
            Chain::named(model, &name)?,
        ))
    };
    Ok(vec![
        builtin_chain("icub", "right_arm_torso", "r_palm")?,
        builtin_chain("staubli-tx90l", "arm", "tcp")?,
        builtin_chain("staubli-rx130b", "arm", "tcp")?,
        urdf_chain("ur5.urdf", "base_link", "tool0")?,
        urdf_chain("panda.urdf", "panda_link0", "panda_link8")?,
        urdf_chain("iiwa14.urdf", "iiwa_link_0", "iiwa_link_ee")?,
    ])
}

/// One fit: the whole-range error (mm), its wall time (s) and the starts it ran.
fn fit_once(
    chain: &Chain,
    samples: usize,
    noise_mm: f64,
    seed: u64,
    eval_samples: usize,
) -> Result<(f64, f64, usize)> {
    let t = Instant::now();
    let data = babble(
        chain,
        &BabbleParams {
            samples,
            seed,
            noise_mm,
            ..BabbleParams::default()
        },
    )?;
    let params = ChainFitParams {
        seed,
        ..ChainFitParams::default()
    };
    let (schema, fit) = fit_chain_schema(&data, Some(chain), false, &params, &mut |_, _| true)?;
    let wall = t.elapsed().as_secs_f64();
    let e = evaluate(&schema, chain, eval_samples, 1_000_003 + seed, None)?;
    Ok((e.rmse_mm, wall, fit.starts.len()))
}

/// Run the report into `dir`.
pub fn chain_report(
    cfg: &ChainReportConfig,
    dir: &ReportDir,
    command: &str,
    log: &mut dyn FnMut(&str),
) -> Result<()> {
    let robots = robots(&cfg.fixtures)?;
    let threads = rayon::current_num_threads();
    let mut md = format!(
        "# The kinematic-chain schema: any body, learnt in seconds, valid everywhere\n\n\
         Regenerate: `{command}`\n\n\
         Each fit babbles the chain uniformly in its joint limits (seeded), learns a chain schema \
         with the automatic restarts (`ChainFitParams::default()`: random starts screened on 300 \
         samples until one fits exactly or, after at least 16, two agree; the best polished on all \
         the data) and is scored against the TRUE body on {} fresh postures over the whole joint \
         range. Wall times include babbling and all the starts, on {threads} threads of this \
         machine. A fit is global when its error is at most {GLOBAL_MM} mm.\n\n",
        cfg.eval_samples
    );
    md.push_str(&format!(
        "## Noiseless, {} samples, {} seeds per robot\n\n\
         | robot | DoF | RMSE seed 1 (mm) | wall seed 1 (s) | global fits | worst RMSE (mm) | median wall (s) | max wall (s) | median starts |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        cfg.samples, cfg.seeds
    ));
    let mut csv = Csv::new(&[
        "robot", "seed", "samples", "noise_mm", "rmse_mm", "wall_s", "starts",
    ]);
    for (name, chain) in &robots {
        let mut runs = Vec::new();
        for seed in 1..=cfg.seeds {
            let r = fit_once(chain, cfg.samples, 0.0, seed, cfg.eval_samples)?;
            log(&format!(
                "{name} seed {seed}: {:.2e} mm, {:.2} s, {} starts",
                r.0, r.1, r.2
            ));
            csv.row(&[
                name.clone(),
                seed.to_string(),
                cfg.samples.to_string(),
                "0".into(),
                format!("{:e}", r.0),
                format!("{:.3}", r.1),
                r.2.to_string(),
            ]);
            runs.push(r);
        }
        let global = runs.iter().filter(|r| r.0 <= GLOBAL_MM).count();
        let worst = runs.iter().map(|r| r.0).fold(0.0, f64::max);
        let mut walls: Vec<f64> = runs.iter().map(|r| r.1).collect();
        walls.sort_by(f64::total_cmp);
        let mut starts: Vec<usize> = runs.iter().map(|r| r.2).collect();
        starts.sort();
        md.push_str(&format!(
            "| {name} | {} | {:.1e} | {:.2} | {global} / {} | {:.1e} | {:.2} | {:.2} | {} |\n",
            chain.dof(),
            runs[0].0,
            runs[0].1,
            runs.len(),
            worst,
            walls[walls.len() / 2],
            walls[walls.len() - 1],
            starts[starts.len() / 2],
        ));
    }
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
    for (name, chain) in &robots {
        md.push_str(&format!("| {name} |"));
        let mut pts = Vec::new();
        for &n in &cfg.noise_sizes {
            let mut errs = Vec::new();
            for seed in 1..=cfg.noise_seeds {
                let r = fit_once(chain, n, cfg.noise_mm, seed, cfg.eval_samples)?;
                log(&format!(
                    "{name} {n} samples, {} mm noise, seed {seed}: {:.4} mm, {:.2} s",
                    cfg.noise_mm, r.0, r.1
                ));
                csv.row(&[
                    name.clone(),
                    seed.to_string(),
                    n.to_string(),
                    cfg.noise_mm.to_string(),
                    format!("{:e}", r.0),
                    format!("{:.3}", r.1),
                    r.2.to_string(),
                ]);
                errs.push(r);
            }
            let mean = errs.iter().map(|r| r.0).sum::<f64>() / errs.len() as f64;
            let worst = errs.iter().map(|r| r.0).fold(0.0, f64::max);
            let wall = errs.iter().map(|r| r.1).sum::<f64>() / errs.len() as f64;
            md.push_str(&format!(" {mean:.3} ({worst:.3}; {wall:.1} s) |"));
            pts.push((n as f64, mean));
        }
        md.push('\n');
        series.push((name.clone(), pts));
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
