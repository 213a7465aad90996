//! The body in a physical world: per world, the schema's error learnt from the camera's
//! sightings against the observations, the description's beside it, reaches open and closed
//! loop, and the simulation's speed ([`crate::tasks::world_run::figures`]).

use super::{Csv, ReportDir};
use crate::error::Result;
use crate::tasks::world_run::{Driver, WorldFigures};

/// One world's figures, with its name and file.
pub struct WorldEntry<'a> {
    /// The world's name in the tables.
    pub name: &'a str,
    /// The world file.
    pub file: &'a str,
    /// What it gave.
    pub figures: &'a WorldFigures,
}

/// The share (%) of misses `v` (mm) within `mm`.
pub fn within(v: &[f64], mm: f64) -> f64 {
    100.0 * v.iter().filter(|m| **m <= mm).count() as f64 / v.len().max(1) as f64
}

/// The median of `v` (NaN when empty).
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Write `world.md` and `world_curve.csv`, `world_reaches.csv` into `dir`.
pub fn world_report(
    entries: &[WorldEntry<'_>],
    engine: &str,
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    let mut md = format!(
        "# The body in a physical world ({engine})\n\nCommand: `{command}`\n\n\
         Each world is a world file under examples/worlds/. The learner and the controller get \
         joint encoders and the markers the detector finds in the camera's frames; the world's \
         ground truth judges every figure: errors are RMSE over fresh looks against the true \
         marker positions as the robot's believed frame holds them.\n\n\
         ## Schema learnt from the camera vs observations\n\n\
         | world | observations | learnt RMSE (mm) | description (mm) |\n|---|---|---|---|\n"
    );
    let mut curve = Csv::new(&[
        "world",
        "observations",
        "learnt_rmse_mm",
        "description_rmse_mm",
    ]);
    for e in entries {
        for p in &e.figures.curve.points {
            md.push_str(&format!(
                "| {} | {} | {:.3} | {:.1} |\n",
                e.name, p.observations, p.rmse_mm, e.figures.curve.nominal_rmse_mm
            ));
            curve.row(&[
                e.name.to_string(),
                p.observations.to_string(),
                format!("{:.4}", p.rmse_mm),
                format!("{:.4}", e.figures.curve.nominal_rmse_mm),
            ]);
        }
    }
    md.push_str(
        "\n## Reaches, as the world measures them\n\n\
         Goals: where the description puts the hand for postures in the middle 80 % of each \
         joint's range. Open loop: the body model's motion played through the servos. Closed: \
         then up to 5 corrections of the virtual target by what is left, the hand as the camera \
         sees it (or, hidden, as the body model puts it at the encoders' reading).\n\n\
         | world | driver | goals | open: within 2 mm / median | closed: within 2 mm / median | hand seen at the end |\n\
         |---|---|---|---|---|---|\n",
    );
    let mut reaches = Csv::new(&[
        "world",
        "driver",
        "goal_x_m",
        "goal_y_m",
        "goal_z_m",
        "open_miss_mm",
        "closed_miss_mm",
        "corrections",
        "seen",
    ]);
    for e in entries {
        for d in [Driver::Description, Driver::Learnt] {
            let rs: Vec<_> = e
                .figures
                .run
                .reaches
                .iter()
                .filter(|r| r.driver == d)
                .collect();
            let open: Vec<f64> = rs.iter().map(|r| r.open_miss_m * 1e3).collect();
            let closed: Vec<f64> = rs.iter().map(|r| r.closed_miss_m * 1e3).collect();
            md.push_str(&format!(
                "| {} | {} ({} obs.) | {} | {:.1} % / {:.3} mm | {:.1} % / {:.3} mm | {:.0} % |\n",
                e.name,
                d.name(),
                if d == Driver::Learnt {
                    e.figures.run.babbled.observed.data.len()
                } else {
                    0
                },
                rs.len(),
                within(&open, 2.0),
                median(open.clone()),
                within(&closed, 2.0),
                median(closed.clone()),
                100.0 * rs.iter().filter(|r| r.seen).count() as f64 / rs.len().max(1) as f64
            ));
            for r in rs {
                reaches.row(&[
                    e.name.to_string(),
                    d.name().to_string(),
                    format!("{:.6}", r.goal[0]),
                    format!("{:.6}", r.goal[1]),
                    format!("{:.6}", r.goal[2]),
                    format!("{:.4}", r.open_miss_m * 1e3),
                    format!("{:.4}", r.closed_miss_m * 1e3),
                    r.corrections.to_string(),
                    (r.seen as u8).to_string(),
                ]);
            }
        }
    }
    md.push_str(
        "\n## Speed\n\n| world | looks babbled (complete) | babbling: simulated s / wall s | camera frames / wall s |\n|---|---|---|---|\n",
    );
    for e in entries {
        let c = &e.figures.curve;
        md.push_str(&format!(
            "| {} | {} ({}) | {:.1} / {:.1} ({:.2}× real time) | {:.1} |\n",
            e.name,
            c.looks,
            c.looks - c.incomplete,
            c.sim_seconds,
            c.wall_seconds,
            c.sim_seconds / c.wall_seconds.max(1e-9),
            c.looks as f64 / c.wall_seconds.max(1e-9)
        ));
    }
    md.push_str("\nWorld files: ");
    md.push_str(
        &entries
            .iter()
            .map(|e| format!("`{}`", e.file))
            .collect::<Vec<_>>()
            .join(", "),
    );
    md.push('\n');
    dir.write("world.md", &md)?;
    dir.write("world_curve.csv", &curve.finish())?;
    dir.write("world_reaches.csv", &reaches.finish())?;
    Ok(())
}
