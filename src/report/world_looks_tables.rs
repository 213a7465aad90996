//! Fewer looks in a physical world ([`crate::tasks::experiments::world_looks`]): error against
//! looks, active beside random, the looks kept, the 95 % band's coverage and the planning time,
//! as Markdown and CSV.

use super::looks_tables::median_max;
use super::{Csv, ReportDir};
use crate::error::Result;
use crate::tasks::experiments::world_looks::{WorldLooksConfig, WorldLooksResult};
use crate::tasks::world_run::WorldLookPoint;

const CHOICES: [&str; 2] = ["active", "random"];

/// Writes `world_looks.md` and `world_looks.csv`.
pub fn write_world_looks(
    cfg: &WorldLooksConfig,
    worlds: &[WorldLooksResult],
    engine: &str,
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    let mut md = format!(
        "# Fewer looks in a physical world ({engine})\n\nCommand: `{command}`\n\n\
         Each world is a world file under examples/worlds/. A look is a motion: the posture \
         commanded to position servos that sag under gravity, the body settled, the encoders \
         read and a 640×480 frame rendered, the markers found in its pixels. A frame in which a \
         marker is hidden or out of view is not learnt from, but the motion is spent. Each run \
         babbles its first looks, fits, then makes {} looks at a time: **active**, where they \
         most reduce the schema's predicted variance over the whole joint range \
         (`observe::active`), or **random**, uniform in the limits. Both keep every marker \
         inside the camera's view as it is stated to the robot (a twentieth of the image in \
         from the border), where the schema so far puts them (the description before the \
         first fit), and the description's links, capsules of the world file's link radius, \
         clear of one another (`observe::feasible`). The schema is learnt from the encoders' \
         readings and the seen positions alone. Error: RMSE at the effector (the first point) \
         over fresh babbled looks that showed every marker, against the true markers; median \
         (worst) over {} seeds. Kept: looks that showed every marker (median). Coverage: the \
         share of the fresh points, pooled over the seeds, whose true error lies within the \
         schema's own predicted 95 % radius, ± its standard error over the seeds (a seed's \
         points share one schema, so the seeds, not the points, are the independent draws).\n\n\
         | world | looks | active | random | random / active | kept active / random | coverage active / random | ms to choose a look (active) |\n\
         |---|---|---|---|---|---|---|---|\n",
        cfg.batch, cfg.seeds,
    );
    let mut csv = Csv::new(&[
        "world",
        "seed",
        "choice",
        "looks",
        "kept",
        "rmse_mm",
        "coverage",
        "predicted_mm",
        "plan_ms",
    ]);
    for w in worlds {
        for (seed, run) in w.runs.iter().enumerate() {
            for (choice, points) in CHOICES.iter().zip(run) {
                for p in points {
                    csv.row(&[
                        w.name.to_string(),
                        (seed + 1).to_string(),
                        choice.to_string(),
                        p.looks.to_string(),
                        p.kept.to_string(),
                        p.judged.rmse_mm.to_string(),
                        p.judged.coverage.to_string(),
                        p.judged.predicted_mm.to_string(),
                        p.judged.plan_ms.to_string(),
                    ]);
                }
            }
        }
        for &size in &cfg.sizes {
            let [a, r] = w.at(size);
            if a.is_empty() || r.is_empty() {
                continue;
            }
            let kept = |points: &[&WorldLookPoint]| {
                let mut v: Vec<usize> = points.iter().map(|p| p.kept).collect();
                v.sort_unstable();
                v[v.len() / 2]
            };
            let (am, aw) = median_max(&a, |p| p.judged.rmse_mm);
            let (rm, rw) = median_max(&r, |p| p.judged.rmse_mm);
            let (ac, rc) = (pooled(&a), pooled(&r));
            let (plan, _) = median_max(&a, |p| p.judged.plan_ms);
            md += &format!(
                "| {} | {size} | {am:.3} ({aw:.3}) mm | {rm:.3} ({rw:.3}) mm | {:.2}× | {} / {} | {:.1} ± {:.1} / {:.1} ± {:.1} % | {plan:.1} |\n",
                w.name,
                rm / am,
                kept(&a),
                kept(&r),
                100.0 * ac.0,
                100.0 * ac.1,
                100.0 * rc.0,
                100.0 * rc.1,
            );
        }
    }
    md += "\nCoverage over every size and both ways, pooled over the seeds (± its standard error \
           over the seeds, each seed's runs averaged):";
    for w in worlds {
        let all: Vec<&WorldLookPoint> = w.runs.iter().flat_map(|r| r.iter().flatten()).collect();
        let per_seed: Vec<f64> = w
            .runs
            .iter()
            .map(|r| {
                let v: Vec<&WorldLookPoint> = r.iter().flatten().collect();
                pooled(&v).0
            })
            .collect();
        let (c, se) = (pooled(&all).0, standard_error(&per_seed));
        md += &format!(" {} {:.1} ± {:.1} %;", w.name, 100.0 * c, 100.0 * se);
    }
    md.pop();
    md += ".\n";
    md += "\n| world | first looks babbled | link radius | fresh looks judged on | looking: simulated s / wall s |\n|---|---|---|---|---|\n";
    for w in worlds {
        md += &format!(
            "| {} | {} | {} mm | {} | {:.1} / {:.1} |\n",
            w.name,
            w.initial,
            w.link_radius * 1e3,
            w.fresh,
            w.sim_seconds,
            w.wall_seconds
        );
    }
    md += "\nPer-seed figures: `world_looks.csv`. World files: ";
    md += &worlds
        .iter()
        .map(|w| format!("`{}`", w.file))
        .collect::<Vec<_>>()
        .join(", ");
    md += "\n";
    dir.write("world_looks.md", &md)?;
    dir.write("world_looks.csv", &csv.finish())?;
    Ok(())
}

/// The share of fresh points within the band, pooled over `v` (each run judges as many fresh
/// points, so the mean is the pooled share), and its standard error over the runs.
fn pooled(v: &[&WorldLookPoint]) -> (f64, f64) {
    let c: Vec<f64> = v.iter().map(|p| p.judged.coverage).collect();
    (
        c.iter().sum::<f64>() / c.len().max(1) as f64,
        standard_error(&c),
    )
}

/// The standard error of the mean of `v` (0 for fewer than two values).
fn standard_error(v: &[f64]) -> f64 {
    let n = v.len() as f64;
    if v.len() < 2 {
        return 0.0;
    }
    let mean = v.iter().sum::<f64>() / n;
    (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt()
}
