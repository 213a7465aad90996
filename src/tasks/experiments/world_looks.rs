//! Fewer looks in a physical world (MuJoCo, feature `mujoco`): per world, the schema learnt from
//! looks chosen where it is least sure beside looks babbled at random, each look a motion the
//! servos make (and sag in) and a rendered frame the detector reads, a frame with a marker
//! hidden or out of view still a motion spent. Chosen and babbled looks alike keep the markers
//! in the camera's view and the links clear of one another.

use super::Progress;
use crate::error::Result;
use crate::tasks::world_run::WorldLookPoint;

/// What the report runs.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldLooksConfig {
    /// Looks (motions) at which each schema is fitted and judged.
    pub sizes: Vec<usize>,
    /// Seeds: one active and one random run each.
    pub seeds: u64,
    /// Fresh looks (babbled; those showing every marker kept) the schemas are judged on.
    pub fresh: usize,
    /// Looks chosen per batch.
    pub batch: usize,
}

impl Default for WorldLooksConfig {
    fn default() -> Self {
        WorldLooksConfig {
            sizes: vec![40, 60, 100],
            seeds: 5,
            fresh: 100,
            batch: 5,
        }
    }
}

impl WorldLooksConfig {
    /// Small sizes, to check the pipeline.
    pub fn quick(self) -> Self {
        WorldLooksConfig {
            sizes: vec![40, 60],
            seeds: 2,
            fresh: 30,
            ..self
        }
    }
}

/// One world of the report.
#[derive(Debug, Clone)]
pub struct WorldLooksResult {
    /// Its name in the tables.
    pub name: &'static str,
    /// Its world file.
    pub file: &'static str,
    /// Babbled looks before the first fit.
    pub initial: usize,
    /// The links' radius the postures kept clear with (m).
    pub link_radius: f64,
    /// Fresh looks the schemas were judged on (those that showed every marker).
    pub fresh: usize,
    /// Per seed: the active run's checkpoints, then the random run's.
    pub runs: Vec<[Vec<WorldLookPoint>; 2]>,
    /// Simulated seconds of all the looking.
    pub sim_seconds: f64,
    /// Wall seconds of all the looking.
    pub wall_seconds: f64,
}

impl WorldLooksResult {
    /// The checkpoints at `size` looks over the seeds: the active runs', then the random runs'.
    pub fn at(&self, size: usize) -> [Vec<&WorldLookPoint>; 2] {
        let pick = |c: usize| {
            self.runs
                .iter()
                .filter_map(|r| r[c].iter().find(|p| p.looks == size))
                .collect()
        };
        [pick(0), pick(1)]
    }
}

/// Every world's looking, active against random.
#[cfg(not(feature = "mujoco"))]
pub fn world_looks(_: &WorldLooksConfig, _: Progress) -> Result<Vec<WorldLooksResult>> {
    Err(crate::Error::Invalid(
        "report world-looks runs in MuJoCo; build with `scripts/mujoco-lib.sh && cargo build \
         --release --features mujoco`"
            .into(),
    ))
}

/// Every world's looking, active against random.
#[cfg(feature = "mujoco")]
pub fn world_looks(cfg: &WorldLooksConfig, log: Progress) -> Result<Vec<WorldLooksResult>> {
    use crate::observe::active::LookParams;
    use crate::observe::looking::{Choice, LookingParams};
    use crate::tasks::world_run::{WorldLookingParams, learn_by_looking_in};
    use crate::world::file::WorldSetup;
    use crate::world::{Settle, babble};
    let mut got = Vec::new();
    for (name, file) in super::world::WORLDS {
        let with = |e: crate::Error| crate::Error::Invalid(format!("world {file}: {e}"));
        let setup = WorldSetup::load(std::path::Path::new(file))?;
        let nominal = &setup.body.nominal;
        let mut w = setup.mujoco()?;
        let settle = Settle::default();
        let fresh = babble(
            &mut w,
            nominal,
            cfg.fresh,
            0xf4e5,
            None,
            &settle,
            &mut |_| true,
        )
        .map_err(with)?
        .observed;
        let initial = LookingParams::default_initial(nominal)?;
        let mut runs = Vec::new();
        let (mut sim_seconds, mut wall_seconds) = (0.0, 0.0);
        for seed in 1..=cfg.seeds {
            let params = WorldLookingParams {
                checkpoints: cfg.sizes.clone(),
                batch: cfg.batch,
                seed,
                link_radius: Some(setup.scene.link_radius),
                ..WorldLookingParams::default()
            };
            let mut run = |choice: Choice| -> Result<Vec<WorldLookPoint>> {
                let r =
                    learn_by_looking_in(&mut w, nominal, choice, &params, &fresh, &mut |_| true)
                        .map_err(with)?;
                sim_seconds += r.sim_seconds;
                wall_seconds += r.wall_seconds;
                Ok(r.points)
            };
            let active = run(Choice::Active(LookParams {
                seed,
                ..LookParams::default()
            }))?;
            let random = run(Choice::Random)?;
            for (a, r) in active.iter().zip(&random) {
                log(&format!(
                    "{name}, seed {seed}: {} looks: active {:.3} mm ({} kept), random {:.3} mm ({} kept)",
                    a.looks, a.judged.rmse_mm, a.kept, r.judged.rmse_mm, r.kept
                ));
            }
            runs.push([active, random]);
        }
        got.push(WorldLooksResult {
            name,
            file,
            initial,
            link_radius: setup.scene.link_radius,
            fresh: fresh.data.len(),
            runs,
            sim_seconds,
            wall_seconds,
        });
    }
    Ok(got)
}
