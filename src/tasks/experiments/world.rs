//! The body in a physical world (MuJoCo, feature `mujoco`): per world the schema learnt from the
//! camera, reaches open and closed loop and the speed ([`crate::tasks::world_run::figures`]);
//! each world followed through a tool, a bend and a slip, and where the wall time goes; the
//! fuse-box assembly with contact in MuJoCo and in the computed world.

use super::Progress;
#[cfg(not(feature = "mujoco"))]
use crate::error::Error;
use crate::error::Result;
use crate::tasks::world_run::{Recovery, WorldFigures, WorldSpeed};

/// The report's worlds: name, world file.
pub const WORLDS: [(&str, &str); 3] = [
    ("UR5", "examples/worlds/ur5.toml"),
    ("Panda with a tool", "examples/worlds/panda-tool.toml"),
    ("iCub arm and torso", "examples/worlds/icub-arm-torso.toml"),
];

/// The engine the worlds run in, as the reports name it.
pub const ENGINE: &str = "MuJoCo 3.17";

/// A world's change recovery and speed.
pub struct WorldExtra {
    /// Changes struck mid-run and followed ([`crate::tasks::world_run::recovery`]).
    pub recovery: Recovery,
    /// Where the wall time goes ([`crate::tasks::world_run::speed`]).
    pub speed: WorldSpeed,
    /// One 640×480 frame rendered and read (ms) with MuJoCo's default 4× multisampling and
    /// without (as the world renders), and the detector on it (ms).
    pub frame_ms: Option<[f64; 3]>,
}

/// One world of the report.
pub struct WorldResult {
    /// Its name in the tables.
    pub name: &'static str,
    /// Its world file.
    pub file: &'static str,
    /// The learning curve, the reaches and the babbling's speed (`report world` only).
    pub figures: Option<WorldFigures>,
    /// The change recovery and speed.
    pub extra: WorldExtra,
}

/// One assembly cell in one world.
pub struct AssemblyCellResult {
    /// The cell's name in the tables.
    pub name: &'static str,
    /// The world it ran in: "MuJoCo" or "computed".
    pub world: &'static str,
    /// The world file and the scene.
    pub files: String,
    /// The paper's overall success on its real cell (%).
    pub paper_pct: f64,
    /// What it gave.
    pub figures: crate::tasks::assembly::cells::CellFigures,
}

#[cfg(not(feature = "mujoco"))]
fn needs_mujoco(what: &str) -> Error {
    Error::Invalid(format!(
        "{what} runs in MuJoCo; build with `scripts/mujoco-lib.sh && cargo build --release \
         --features mujoco`"
    ))
}

/// Every world's figures (`targets` goals, default 100; 10 when `quick`) with its change
/// recovery and speed.
pub fn world(quick: bool, targets: Option<usize>, log: Progress) -> Result<Vec<WorldResult>> {
    worlds(quick, Some(targets), log)
}

/// Every world's change recovery and speed alone.
pub fn world_recovery(quick: bool, log: Progress) -> Result<Vec<WorldResult>> {
    worlds(quick, None, log)
}

#[cfg(not(feature = "mujoco"))]
fn worlds(_: bool, _: Option<Option<usize>>, _: Progress) -> Result<Vec<WorldResult>> {
    Err(needs_mujoco("report world"))
}

/// The worlds, with their figures when `figures` gives the goals.
#[cfg(feature = "mujoco")]
fn worlds(quick: bool, figures: Option<Option<usize>>, log: Progress) -> Result<Vec<WorldResult>> {
    use crate::tasks::world_run::WorldRunParams;
    use crate::world::file::WorldSetup;
    let counts: &[usize] = if quick { &[50, 100] } else { &[50, 200, 2000] };
    let mut got = Vec::new();
    for (name, file) in WORLDS {
        let with = |e: crate::Error| crate::Error::Invalid(format!("world {file}: {e}"));
        let setup = WorldSetup::load(std::path::Path::new(file))?;
        let figures = match figures {
            Some(targets) => {
                let params = WorldRunParams {
                    looks: if quick { 100 } else { 200 },
                    check_looks: if quick { 30 } else { 100 },
                    goals: targets.unwrap_or(if quick { 10 } else { 100 }),
                    link_radius: Some(setup.scene.link_radius),
                    ..WorldRunParams::default()
                };
                let mut w = setup.mujoco()?;
                let f = crate::tasks::world_run::figures(
                    &mut w,
                    &setup.body.nominal,
                    counts,
                    &params,
                    &mut |stage, i, n| {
                        if i % 100 == 0 {
                            log(&format!("{name}: {stage} {i}/{n}"));
                        }
                        true
                    },
                )
                .map_err(with)?;
                Some(f)
            }
            None => None,
        };
        let extra = world_extras(name, &setup, quick, log).map_err(with)?;
        got.push(WorldResult {
            name,
            file,
            figures,
            extra,
        });
    }
    Ok(got)
}

/// The changes each report world is followed through (chain joints 0-based), "no change" first:
/// for "UR5", "Panda with a tool" and (any other name) the iCub's arm and torso. The UR5 carries
/// two markers, and a grasp moves every point, so it gets no tool.
pub fn world_changes(
    name: &str,
) -> Vec<(&'static str, Option<crate::tasks::on_real_body::Change>)> {
    use crate::tasks::on_real_body::Change;
    let bend = |joint: usize, axis: [f64; 3]| Change::Bend {
        joint,
        axis,
        deg: 3.0,
    };
    let slip = |joint: usize| Change::Slip { joint, deg: 2.0 };
    let (bent, slipped) = ("the forearm bent 3°", "the elbow encoder slipped 2°");
    let mut v = vec![("no change", None)];
    v.extend(match name {
        "UR5" => vec![
            (bent, Some(bend(3, [0.0, 1.0, 0.0]))),
            (slipped, Some(slip(2))),
        ],
        "Panda with a tool" => vec![
            ("the tool slid 50 mm", Some(Change::Grasp([0.0, 0.0, 50.0]))),
            (bent, Some(bend(4, [1.0, 0.0, 0.0]))),
            (slipped, Some(slip(3))),
        ],
        _ => vec![
            (
                "a 150 mm tool grasped",
                Some(Change::Grasp([0.0, 0.0, 150.0])),
            ),
            (bent, Some(bend(7, [0.0, 1.0, 0.0]))),
            (slipped, Some(slip(6))),
        ],
    });
    v
}

/// A report world's change recovery, speed and frame cost, in MuJoCo.
#[cfg(feature = "mujoco")]
fn world_extras(
    name: &str,
    setup: &crate::world::file::WorldSetup,
    quick: bool,
    log: Progress,
) -> Result<WorldExtra> {
    use crate::tasks::world_run::{RecoveryParams, recovery, speed};
    let changes = world_changes(name);
    let names: Vec<&str> = changes.iter().map(|c| c.0).collect();
    let params = if quick {
        RecoveryParams {
            learn_looks: 120,
            check_looks: 20,
            after_looks: 40,
            streams: 2,
            link_radius: Some(setup.scene.link_radius),
            ..RecoveryParams::default()
        }
    } else {
        RecoveryParams {
            link_radius: Some(setup.scene.link_radius),
            ..RecoveryParams::default()
        }
    };
    let mut w = setup.mujoco()?;
    let r = recovery(
        &mut w,
        &setup.body.nominal,
        &names,
        &mut |w, k| {
            let mut s = setup.clone();
            if let Some(c) = &changes[k].1 {
                c.apply(&mut s.body)?;
            }
            s.carry_change(w)
        },
        &params,
        &mut |stage, i, n| {
            if i % 100 == 0 {
                log(&format!("{name}: recovery, {stage} {i}/{n}"));
            }
            true
        },
    )?;
    // The speed on the body as it was learnt.
    setup.carry_change(&mut w)?;
    let (looks, reaches, frames) = if quick { (30, 3, 5) } else { (200, 20, 30) };
    let sp = speed(
        &mut w,
        &setup.body.nominal,
        looks,
        reaches,
        10.0,
        params.seed,
        &params.settle,
    )?;
    let (multi, find) = w.frame_cost(4, frames)?;
    let (single, _) = w.frame_cost(0, frames)?;
    log(&format!(
        "{name}: recovery {:.0} s wall; frame {multi:.1} ms 4× multisampled, {single:.1} ms not; reaching at {:.2}× real time",
        r.wall_seconds,
        sp.follow_sim_s / sp.follow_wall_s.max(1e-9)
    ));
    Ok(WorldExtra {
        recovery: r,
        speed: sp,
        frame_ms: Some([multi, single, find]),
    })
}

/// The assembly cells in MuJoCo: the world file of the inserting arm, the scene, the paper's
/// overall success on its real cell (%).
pub const CELLS: [(&str, &str, &str, f64); 2] = [
    (
        "iCub",
        "examples/worlds/icub-arm-torso.toml",
        "icub-fuse-box",
        60.0,
    ),
    (
        "two TX90L",
        "examples/worlds/tx90l-cell.toml",
        "staubli-fuse-box",
        95.0,
    ),
];

/// The fuse-box assembly with contact: built without the `mujoco` feature, an error saying so.
#[cfg(not(feature = "mujoco"))]
pub fn world_assembly(_: bool, _: Option<usize>, _: Progress) -> Result<Vec<AssemblyCellResult>> {
    Err(needs_mujoco("report world-assembly"))
}

/// The fuse-box assembly with contact in MuJoCo and in the computed world: `trials` per cell
/// and driver (default 200; 10 when `quick`).
#[cfg(feature = "mujoco")]
pub fn world_assembly(
    quick: bool,
    trials: Option<usize>,
    log: Progress,
) -> Result<Vec<AssemblyCellResult>> {
    use crate::tasks::assembly::cells::cell_figures;
    use crate::tasks::assembly::physical::PhysicalParams;
    use crate::tasks::scene::Scene;
    use crate::world::file::{Engine, WorldSetup};
    let trials = trials.unwrap_or(if quick { 10 } else { 200 });
    let looks = if quick { 100 } else { 500 };
    let mut got = Vec::new();
    for (name, file, scene, paper) in CELLS {
        let setup = WorldSetup::load(std::path::Path::new(file))?;
        let scene = Scene::builtin(scene)?;
        for (world, engine) in [("MuJoCo", Engine::Mujoco), ("computed", Engine::Kinematic)] {
            let mut last = std::time::Instant::now();
            let figures = cell_figures(
                &setup,
                &scene,
                engine,
                looks,
                trials,
                1,
                &PhysicalParams::default(),
                &mut |stage, i, n| {
                    if last.elapsed().as_secs_f64() > 10.0 {
                        log(&format!("{name} in {world}: {stage} {i}/{n}"));
                        last = std::time::Instant::now();
                    }
                    true
                },
            )
            .map_err(|e| crate::Error::Invalid(format!("cell {name} ({file}) in {world}: {e}")))?;
            got.push(AssemblyCellResult {
                name,
                world,
                files: format!("{file}, {}", scene.name),
                paper_pct: paper,
                figures,
            });
        }
    }
    Ok(got)
}
