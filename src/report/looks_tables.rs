//! Fewer looks' figures ([`crate::tasks::experiments::looks`]): error against looks, active
//! beside random, the 95 % band's coverage and the planning time, as Markdown and CSV.

use super::{Csv, ReportDir};
use crate::error::Result;
use crate::tasks::experiments::looks::{BodyLooks, Judged, LooksConfig, LooksResults};

/// The median and the largest of `f` over the runs.
fn median_max(runs: &[(Judged, Judged)], f: impl Fn(&(Judged, Judged)) -> f64) -> (f64, f64) {
    let mut v: Vec<f64> = runs.iter().map(f).collect();
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[v.len() - 1])
}

/// Writes `looks.md` and `looks.csv`.
pub fn write_looks(
    cfg: &LooksConfig,
    r: &LooksResults,
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    let mut md = format!(
        "# Fewer looks: where to look, and how sure the schema is\n\nCommand: `{command}`\n\n\
         The real iCub and the Panda with its unknown tool (`{}`), seen through the real-body \
         report's camera (2° and 20 mm off, 2 mm noise per axis, 1 % wrong detections, 5 % \
         dropped frames). A look is a motion: a dropped frame still counts. Each run babbles \
         its first looks, fits, then chooses {} looks at a time: **active**, where they most \
         reduce the schema's predicted variance over the whole joint range (I-optimal, \
         `observe::active`, {} candidates), or **random**, uniform in the limits; the schema is \
         refined after each batch and fitted afresh at each size. {} seeds, the same first \
         looks and camera noise stream for both. Error: RMSE over {} fresh whole-range \
         readings against the truth. Coverage: the share of fresh points whose true error lies \
         within the schema's own predicted 95 % radius (first {} readings). {} worker threads.\n\n\
         | body | looks | active median | active worst | random median | random worst | random / active | coverage active | coverage random | predicted 1σ (active) |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
        cfg.examples.display(),
        cfg.batch,
        cfg.look.candidates,
        cfg.seeds,
        cfg.eval_samples,
        cfg.coverage_samples,
        r.threads
    );
    let mut csv = Csv::new(&[
        "body",
        "looks",
        "seed",
        "choice",
        "rmse_mm",
        "coverage",
        "predicted_mm",
        "plan_ms",
    ]);
    for b in &r.bodies {
        for (n, runs) in &b.sizes {
            let (am, aw) = median_max(runs, |r| r.0.rmse_mm);
            let (rm, rw) = median_max(runs, |r| r.1.rmse_mm);
            let (ac, _) = median_max(runs, |r| r.0.coverage);
            let (rc, _) = median_max(runs, |r| r.1.coverage);
            let (ap, _) = median_max(runs, |r| r.0.predicted_mm);
            md += &format!(
                "| {} | {n} | **{am:.3} mm** | {aw:.3} mm | {rm:.3} mm | {rw:.3} mm | {:.2}× | {:.1} % | {:.1} % | {ap:.3} mm |\n",
                b.label,
                rm / am,
                100.0 * ac,
                100.0 * rc
            );
            for (seed, (a, rr)) in runs.iter().enumerate() {
                for (choice, j) in [("active", a), ("random", rr)] {
                    csv.row(&[
                        b.label.into(),
                        n.to_string(),
                        seed.to_string(),
                        choice.into(),
                        format!("{:.6}", j.rmse_mm),
                        format!("{:.4}", j.coverage),
                        format!("{:.6}", j.predicted_mm),
                        format!("{:.3}", j.plan_ms),
                    ]);
                }
            }
        }
    }
    let per_body = |f: &dyn Fn(&BodyLooks) -> String| {
        r.bodies
            .iter()
            .map(|b| format!("{} {}", b.label, f(b)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    md += &format!(
        "\nTime to choose one look (the posterior and the choice, batches of {}, alone on the \
         machine, median of 7): {}. The runs above choose theirs with the seeds in parallel \
         (`looks.csv`'s plan_ms).\n\nFirst looks babbled: {}. Per-seed figures: `looks.csv`.\n",
        cfg.batch,
        per_body(&|b| format!("{:.1} ms", b.plan_ms_alone)),
        per_body(&|b| b.initial.to_string())
    );
    dir.write("looks.md", &md)?;
    dir.write("looks.csv", &csv.finish())?;
    Ok(())
}
