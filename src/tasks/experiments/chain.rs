//! The kinematic-chain schema's experiments: noiseless fits of six robots over several
//! seeds (how many find the global fit), and the error against the number of noisy samples. Every error is against the true body on fresh postures over the whole joint
//! range.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use super::Progress;
use crate::babble::{BabbleParams, babble};
use crate::error::Result;
use crate::kinematics::{Chain, builtin, urdf};
use crate::schema::chain_fit::ChainFitParams;
use crate::schema::eval::evaluate;
use crate::schema::fit::fit_chain_schema;

/// A fit is the global one when its whole-range error is at most this (mm).
pub const GLOBAL_MM: f64 = 0.01;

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
pub type Fit = (f64, f64, usize);

/// One fit of `chain` from `samples` babbled with `noise_mm`, scored over the whole range.
fn fit_once(
    chain: &Chain,
    samples: usize,
    noise_mm: f64,
    seed: u64,
    eval_samples: usize,
) -> Result<Fit> {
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

/// One robot's fits.
pub struct RobotFits {
    /// The robot's name in the tables.
    pub name: String,
    /// Its joints.
    pub dof: usize,
    /// Noiseless fits, seed 1 first.
    pub noiseless: Vec<Fit>,
    /// Per sample count of the noise curve, its fits (seed 1 first).
    pub noisy: Vec<(usize, Vec<Fit>)>,
}

/// The chain experiment: every robot's fits, and the threads they ran on.
pub struct ChainResults {
    /// Threads of this machine the fits ran on.
    pub threads: usize,
    /// One entry per robot.
    pub robots: Vec<RobotFits>,
}

/// Noiseless fits of each robot over `cfg.seeds` seeds, then the noise curve.
pub fn chain(cfg: &ChainReportConfig, log: Progress) -> Result<ChainResults> {
    let robots = robots(&cfg.fixtures)?;
    let mut out: Vec<RobotFits> = Vec::new();
    for (name, chain) in &robots {
        let mut noiseless = Vec::new();
        for seed in 1..=cfg.seeds {
            let r = fit_once(chain, cfg.samples, 0.0, seed, cfg.eval_samples)?;
            log(&format!(
                "{name} seed {seed}: {:.2e} mm, {:.2} s, {} starts",
                r.0, r.1, r.2
            ));
            noiseless.push(r);
        }
        out.push(RobotFits {
            name: name.clone(),
            dof: chain.dof(),
            noiseless,
            noisy: Vec::new(),
        });
    }
    for ((name, chain), fits) in robots.iter().zip(&mut out) {
        for &n in &cfg.noise_sizes {
            let mut errs = Vec::new();
            for seed in 1..=cfg.noise_seeds {
                let r = fit_once(chain, n, cfg.noise_mm, seed, cfg.eval_samples)?;
                log(&format!(
                    "{name} {n} samples, {} mm noise, seed {seed}: {:.4} mm, {:.2} s",
                    cfg.noise_mm, r.0, r.1
                ));
                errs.push(r);
            }
            fits.noisy.push((n, errs));
        }
    }
    Ok(ChainResults {
        threads: rayon::current_num_threads(),
        robots: out,
    })
}
