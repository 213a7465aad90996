//! Fewer looks' figures ([`crate::tasks::experiments::looks`]): error against looks, active
//! beside random, the 95 % band's coverage and the planning time, as Markdown and CSV.

use super::{Csv, ReportDir};
use crate::error::Result;
use crate::schema::prior::Tolerance;
use crate::tasks::experiments::looks::{BodyLooks, Judged, LooksConfig, LooksResults, RUNS};

/// The median and the largest of `f` over the runs.
pub(super) fn median_max<T>(runs: &[T], f: impl Fn(&T) -> f64) -> (f64, f64) {
    let mut v: Vec<f64> = runs.iter().map(f).collect();
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[v.len() - 1])
}

/// A tolerance as the user states it.
fn stated(t: &Tolerance) -> String {
    format!(
        "encoder zeros {}°, origins {} mm and {}°",
        t.zero_offset_deg, t.origin_mm, t.origin_deg
    )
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
         refined after each batch and fitted afresh at each size. **prior**: the fits are MAP \
         under the description's prior (`schema::prior`) with the tolerances the user states \
         (below; the camera's pose and the tool stay free), and the posterior, the band and \
         the active choice hold it. {} seeds, the same first looks and camera noise stream for \
         every run of a seed. Error: RMSE over {} fresh whole-range readings against the truth, \
         median (worst) over the seeds. Coverage: the median share of fresh points whose true \
         error lies within the schema's own predicted 95 % radius (first {} readings). {} worker \
         threads.{}\n\n\
         | body | looks | active | random | random / active | active, prior | random, prior | random / active, prior | coverage active / random / active, prior / random, prior | predicted 1σ (active, prior) |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
        cfg.examples.display(),
        cfg.batch,
        cfg.look.candidates,
        cfg.seeds,
        cfg.eval_samples,
        cfg.coverage_samples,
        r.threads,
        match cfg.board_mm {
            Some(mm) => format!(
                " **Marker board:** each look sees the effector and three markers {mm} mm along \
                 its axes (`RealBody::with_marker_board`), four points instead of one; the error \
                 is judged at the effector alone, the coverage over all four."
            ),
            None => String::new(),
        }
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
    let mut row = |label: &str, n: usize, seed: usize, choice: &str, j: &Judged| {
        csv.row(&[
            label.into(),
            n.to_string(),
            seed.to_string(),
            choice.into(),
            format!("{:.6}", j.rmse_mm),
            format!("{:.4}", j.coverage),
            format!("{:.6}", j.predicted_mm),
            format!("{:.3}", j.plan_ms),
        ]);
    };
    for b in &r.bodies {
        for (n, runs) in &b.sizes {
            let e: Vec<(f64, f64)> = (0..RUNS.len())
                .map(|i| median_max(runs, |r| r[i].rmse_mm))
                .collect();
            let c: Vec<String> = (0..RUNS.len())
                .map(|i| format!("{:.1}", 100.0 * median_max(runs, |r| r[i].coverage).0))
                .collect();
            let (ap, _) = median_max(runs, |r| r[2].predicted_mm);
            let cell = |(m, w): (f64, f64)| format!("**{m:.3}** ({w:.3}) mm");
            md += &format!(
                "| {} | {n} | {} | {} | {:.2}× | {} | {} | {:.2}× | {} % | {ap:.3} mm |\n",
                b.label,
                cell(e[0]),
                cell(e[1]),
                e[1].0 / e[0].0,
                cell(e[2]),
                cell(e[3]),
                e[3].0 / e[2].0,
                c.join(" / "),
            );
            for (seed, rs) in runs.iter().enumerate() {
                for (choice, j) in RUNS.iter().zip(rs) {
                    row(b.label, *n, seed, choice, j);
                }
            }
        }
    }
    md += &format!(
        "\nThe tolerances stated: {}.\n\n## A mis-stated tolerance\n\nThe active runs with \
         the prior at {} looks, the stated tolerance scaled (too tight below 1, too loose above):\n\n\
         | body | tolerance | error median (worst) | coverage | predicted 1σ |\n|---|---|---|---|---|\n",
        r.bodies
            .iter()
            .map(|b| format!("{} {}", b.label, stated(&b.tolerance)))
            .collect::<Vec<_>>()
            .join("; "),
        cfg.misstated_size
    );
    for b in &r.bodies {
        misstated_rows(cfg, b, &mut md, &mut row);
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
         machine, median of 7), without / with the prior: {}. The runs above choose theirs with \
         the seeds in parallel (`looks.csv`'s plan_ms).\n\nFirst looks babbled: {}. Per-seed \
         figures: `looks.csv`.\n",
        cfg.batch,
        per_body(&|b| format!("{:.1} / {:.1} ms", b.plan_ms_alone[0], b.plan_ms_alone[1])),
        per_body(&|b| b.initial.to_string())
    );
    dir.write("looks.md", &md)?;
    dir.write("looks.csv", &csv.finish())?;
    Ok(())
}

/// The mis-stated tolerance's rows of body `b`, the stated one among them; `row` takes each
/// mis-stated run's CSV line.
fn misstated_rows(
    cfg: &LooksConfig,
    b: &BodyLooks,
    md: &mut String,
    row: &mut dyn FnMut(&str, usize, usize, &str, &Judged),
) {
    let mut lines: Vec<(f64, Vec<Judged>)> = b.misstated.clone();
    if let Some((_, runs)) = b.sizes.iter().find(|(n, _)| *n == cfg.misstated_size) {
        lines.push((1.0, runs.iter().map(|r| r[2]).collect()));
    }
    lines.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (f, runs) in &lines {
        let (m, w) = median_max(runs, |j| j.rmse_mm);
        let (c, _) = median_max(runs, |j| j.coverage);
        let (p, _) = median_max(runs, |j| j.predicted_mm);
        *md += &format!(
            "| {} | {f}× ({}) | **{m:.3}** ({w:.3}) mm | {:.1} % | {p:.3} mm |\n",
            b.label,
            stated(&b.tolerance.scaled(*f)),
            100.0 * c
        );
        if *f != 1.0 {
            for (seed, j) in runs.iter().enumerate() {
                row(
                    b.label,
                    cfg.misstated_size,
                    seed,
                    &format!("active, prior x{f}"),
                    j,
                );
            }
        }
    }
}
