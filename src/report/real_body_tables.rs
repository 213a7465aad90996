//! The body as it really is ([`crate::tasks::experiments::real_body`]): schemas learnt from
//! what a camera sees of a perturbed body against the description, reaching camera-seen
//! targets, following changes online, and the tasks three ways, as Markdown, CSV and SVG.

use super::{Csv, ReportDir, plot};
use crate::error::Result;
use crate::tasks::assembly::AssemblyOutcome;
use crate::tasks::experiments::real_body::{
    CHECK_POSTURES, ChangeRun, ChangeStreams, PairWayRun, RealReportConfig, RealResults, WayRun,
};

/// Error curves (mm, log scale) into `dir/file`.
fn plot_series(
    dir: &ReportDir,
    file: &str,
    title: &str,
    x_label: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<()> {
    plot::lines(
        &dir.path(file),
        title,
        x_label,
        "RMSE against the true body (mm)",
        &plot::named(series),
        true,
    )
}

/// The learning curves' table, CSV and plot, then the reaches' table.
fn curves(
    cfg: &RealReportConfig,
    r: &RealResults,
    dir: &ReportDir,
    md: &mut String,
) -> Result<Csv> {
    md.push_str("## Prediction error against observations seen\n\n| body | description |");
    for n in &cfg.sizes {
        md.push_str(&format!(" {n} obs. |"));
    }
    md.push_str("\n|---|---|");
    md.push_str(&"---|".repeat(cfg.sizes.len()));
    md.push('\n');
    let mut csv = Csv::new(&["body", "observations", "rmse_mm", "max_mm", "fit_s"]);
    let mut curves = Vec::new();
    for b in &r.bodies {
        let label = b.label;
        md.push_str(&format!("| {label} | {:.1} mm |", b.nominal.rmse_mm));
        csv.row(&[
            label.into(),
            "description".into(),
            b.nominal.rmse_mm.to_string(),
            b.nominal.max_mm.to_string(),
            String::new(),
        ]);
        let mut pts = Vec::new();
        for (n, e, secs) in &b.fits {
            md.push_str(&format!(" {:.3} mm |", e.rmse_mm));
            csv.row(&[
                label.into(),
                n.to_string(),
                e.rmse_mm.to_string(),
                e.max_mm.to_string(),
                format!("{secs:.3}"),
            ]);
            pts.push(((*n as f64).log10(), e.rmse_mm));
        }
        md.push('\n');
        curves.push((label.to_string(), pts));
    }
    md.push_str(
        "\nStepanova, Pajdla & Hoffmann 2019 (iCub, simulated, no outliers): about 2 mm with 50 \
         poses, 1 mm with 100. ![error against observations](learning_curve.svg)\n",
    );
    plot_series(
        dir,
        "learning_curve.svg",
        "Chain schema from camera observations: whole-range RMSE vs observations",
        "log10(observations)",
        &curves,
    )?;
    md.push_str(&format!(
        "\n## Reaching camera-seen targets with the true body\n\n{} targets: the points of random \
         true postures as a perfect camera sees them; PMP relaxes the body model to each (10 \
         imagined restarts), and the error is where the TRUE hand then is, as seen.\n\n\
         | body | learnt schema (largest set) | ≤ 1 mm | description | ≤ 1 mm |\n|---|---|---|---|---|\n",
        cfg.targets
    ));
    for b in &r.bodies {
        let (lr, lw, nr, nw) = b.reach;
        md.push_str(&format!(
            "| {} | **{lr:.3} mm** | {:.1} % | {nr:.1} mm | {:.1} % |\n",
            b.label,
            100.0 * lw,
            100.0 * nw
        ));
    }
    Ok(csv)
}

/// Writes real_body.{md,csv}, changes.{csv,svg}, acting.csv and the acting plots into `dir`.
pub fn write_real_body(
    cfg: &RealReportConfig,
    r: &RealResults,
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    let mut md = format!(
        "# The body as it really is: learnt from what the robot sees, followed when it changes\n\n\
         Regenerate: `{command}`\n\n\
         Bodies: `{0}/icub-real.toml` and `{0}/panda-with-tool.toml` (a description plus \
         seeded deviations: encoder zero offsets, joint origins mm and tenths of a degree off, an \
         unknown tool). Camera: `{0}/camera-2deg-20mm.toml` (pose 2° and 20 mm off, 2 mm noise \
         per axis, 1 % wrong detections up to 2 m off, 5 % dropped frames). Schemas are \
         kinematic-chain schemas learnt by `bodyschema train --data` defaults (robust loss) from \
         the camera's observations, in the camera's frame. Errors are against the TRUE body as \
         a perfect camera at the real camera's pose sees it, on {1} fresh readings over the whole \
         joint range.\n\n",
        cfg.examples.display(),
        cfg.eval_samples
    );
    let csv = curves(cfg, r, dir, &mut md)?;
    changes(cfg, &r.changes, &r.streams, dir, &mut md)?;
    acting(cfg, &r.acting, &r.pair, dir, &mut md)?;
    dir.write("real_body.csv", &csv.finish())?;
    dir.write("real_body.md", &md)?;
    Ok(())
}

/// Changes mid-run on the iCub: a tool grasped, the forearm bent, an encoder slipped.
fn changes(
    cfg: &RealReportConfig,
    runs: &[ChangeRun],
    streams: &[ChangeStreams],
    dir: &ReportDir,
    md: &mut String,
) -> Result<()> {
    md.push_str(&format!(
        "\n## Changes mid-run (iCub, the schema learnt from 2,000 observations, then followed \
         online by `schema::adapt`)\n\n\
         After each change the same camera streams {} observations over the whole joint range; \
         the error is the schema's RMSE on {CHECK_POSTURES} fixed fresh readings over the whole range after \
         each one (so anything lost elsewhere shows).\n\n\
         | change | error at the change | after 10 | after 25 | after 50 | first < 1 mm | at the end | kept as | µs per update (mean) |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        cfg.after_change
    ));
    let mut series = Vec::new();
    let mut csv = Csv::new(&[
        "change",
        "observation",
        "error_mm",
        "accepted",
        "change_detected",
    ]);
    for ChangeRun { name, tracked: t } in runs {
        let at = |i: usize| t.error_mm.get(i).copied().unwrap_or(f64::NAN);
        let first = t.error_mm.iter().position(|e| *e < 1.0);
        let kept = t.steps.iter().find_map(|s| s.kept);
        md.push_str(&format!(
            "| {name} | {:.1} mm | {:.2} | {:.2} | **{:.2}** | {} | {:.3} mm | {} | {:.0} |\n",
            at(0),
            at(10),
            at(25),
            at(50),
            first.map_or("never".to_string(), |i| format!("{i} obs.")),
            at(t.error_mm.len() - 1),
            kept.map_or("-".into(), |k| format!("{k:?}")),
            t.update_us
        ));
        for (i, (e, s)) in t.error_mm.iter().zip(&t.steps).enumerate() {
            csv.row(&[
                (*name).into(),
                i.to_string(),
                e.to_string(),
                (s.accepted as u8).to_string(),
                (s.change as u8).to_string(),
            ]);
        }
        series.push((
            name.to_string(),
            t.error_mm
                .iter()
                .enumerate()
                .map(|(i, e)| (i as f64, *e))
                .collect::<Vec<_>>(),
        ));
    }
    stream_table(cfg, streams, md);
    md.push_str("\n![error over time across a change](changes.svg)\n");
    plot_series(
        dir,
        "changes.svg",
        "Following the body across a change: whole-range RMSE per observation",
        "observations after the change",
        &series,
    )?;
    dir.write("changes.csv", &csv.finish())?;
    Ok(())
}

/// The changes over several observation streams.
fn stream_table(cfg: &RealReportConfig, streams: &[ChangeStreams], md: &mut String) {
    let n = cfg.change_streams;
    md.push_str(&format!(
        "\nOver {n} observation streams per change (seeds 100…), {} observations each:\n\n\
         | change | first < 1 mm, median | worst | streams under 1 mm after 50 | worst at the end |\n\
         |---|---|---|---|---|\n",
        cfg.after_change
    ));
    for s in streams {
        let mut reached: Vec<usize> = s.firsts.iter().flatten().copied().collect();
        reached.sort_unstable();
        let never = s.firsts.len() - reached.len();
        let median = s.firsts.len() / 2;
        let show = |i: Option<&usize>| i.map_or("never".to_string(), |v| format!("{v} obs."));
        md.push_str(&format!(
            "| {} | {} | {} | {} / {n} | {:.2} mm |\n",
            s.name,
            show(reached.get(median)),
            if never > 0 {
                format!("never in {never}")
            } else {
                show(reached.last())
            },
            s.under,
            s.worst_end
        ));
    }
}

fn ok(o: &AssemblyOutcome) -> bool {
    o.pick && o.insertion
}

/// The share of `r` for which `f` holds, 0–1.
fn rate(r: &[AssemblyOutcome], f: &dyn Fn(&AssemblyOutcome) -> bool) -> f64 {
    r.iter().filter(|o| f(o)).count() as f64 / r.len().max(1) as f64
}

/// RMSE (mm) of the errors `e` and the share within 1 mm.
fn reach_stats(e: &[f64]) -> (f64, f64) {
    let n = e.len().max(1) as f64;
    (
        (e.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
        e.iter().filter(|v| **v <= 1.0).count() as f64 / n,
    )
}

/// One CSV row per trial of `task`, its error and success.
fn trial_rows(csv: &mut Csv, way: &str, task: &str, trials: impl Iterator<Item = (f64, bool)>) {
    for (i, (e, success)) in trials.enumerate() {
        csv.row(&[
            way.into(),
            task.into(),
            i.to_string(),
            e.to_string(),
            u8::from(success).to_string(),
        ]);
    }
}

/// One way's row of the acting table, its CSV rows, and its success and reach series.
fn acting_row(
    cfg: &RealReportConfig,
    w: &WayRun,
    md: &mut String,
    csv: &mut Csv,
) -> (plot::Points, plot::Points) {
    let (name, reach, aligns, runs) = (w.name, &w.reach, &w.aligns, &w.assemblies);
    let half = cfg.acting_reaches / 2;
    let (r1, w1) = reach_stats(&reach[..half]);
    let (r2, w2) = reach_stats(&reach[half..]);
    let align_ok =
        aligns.iter().filter(|a| a.error_mm <= 5.0).count() as f64 / aligns.len().max(1) as f64;
    let loops = aligns.iter().map(|a| a.loops as f64).sum::<f64>() / aligns.len().max(1) as f64;
    let sh = cfg.acting_assemblies / 2;
    let (s1, s2) = (rate(&runs[..sh], &ok), rate(&runs[sh..], &ok));
    let looks = w
        .looks
        .map_or("-".into(), |(all, rejected)| format!("{all} ({rejected})"));
    md.push_str(&format!(
        "| {name} | {r1:.3} mm | {:.1} % | {r2:.3} mm | {:.1} % | {:.1} % | {loops:.1} | {:.1} % / {:.1} % | {looks} |\n",
        100.0 * w1,
        100.0 * w2,
        100.0 * align_ok,
        100.0 * s1,
        100.0 * s2
    ));
    trial_rows(csv, name, "reach", reach.iter().map(|e| (*e, *e <= 1.0)));
    trial_rows(
        csv,
        name,
        "align",
        aligns.iter().map(|a| (a.error_mm, a.error_mm <= 5.0)),
    );
    trial_rows(
        csv,
        name,
        "assembly",
        runs.iter().map(|o| (o.insertion_error_mm, ok(o))),
    );
    // Assembly success over the run, in windows of a tenth of it.
    let w = (runs.len() / 10).max(1);
    let success = runs
        .chunks(w)
        .enumerate()
        .map(|(i, c)| ((i * w + c.len() / 2) as f64, 100.0 * rate(c, &ok)))
        .collect();
    // The reach error over the run, RMSE over windows of 20.
    let errors = reach
        .chunks(20)
        .enumerate()
        .map(|(i, w)| ((i * 20 + w.len() / 2) as f64, reach_stats(w).0.max(1e-3)))
        .collect();
    (success, errors)
}

/// How many trials failed at each stage, as `stage: n; …` (empty when none failed).
fn failure_kinds(runs: &[AssemblyOutcome]) -> Vec<String> {
    let mut why = std::collections::BTreeMap::<String, usize>::new();
    for o in runs.iter().filter(|o| !ok(o)) {
        let stage = o
            .failure
            .as_ref()
            .map_or("unknown".to_string(), |f| f.stage.to_string());
        *why.entry(stage).or_default() += 1;
    }
    why.iter().map(|(w, n)| format!("{w}: {n}")).collect()
}

/// The tasks on the real iCub, three ways side by side, with the forearm bent 3° half-way.
fn acting(
    cfg: &RealReportConfig,
    ways: &[WayRun],
    pair: &[PairWayRun],
    dir: &ReportDir,
    md: &mut String,
) -> Result<()> {
    md.push_str(&format!(
        "\n## Acting with a body that is not its description (iCub, `{}`)\n\n\
         Three ways side by side: the description; the chain schema learnt from 2,000 camera \
         observations before the run, kept as it is; and that schema followed online through \
         the run (`tasks::on_real_body`: every look the camera takes at the hand goes to \
         `schema::adapt`). Half-way through each run the forearm bends 3° (the link before the \
         wrist). The camera is the real one (pose 2° and 20 mm off, 2 mm noise; its wrong \
         detections and dropped frames reach the filter but not the task loops). Errors are \
         against the true body.\n\n\
         - reaching: {} camera-seen targets one after the other (Table 3-style; the error is the \
           true hand from the target);\n\
         - alignment (Fig. 8): {} trials of the perception–action loop bringing a fuse held \
           40 mm below the palm over a hole, tolerance 5 mm;\n\
         - assembly: {} random layouts of the built-in scene `{}` (pick, push when needed, \
           insert; success as in `bodyschema task`).\n\n\
         | way | reach RMSE, first half | ≤ 1 mm | reach RMSE after the bend | ≤ 1 mm | alignment success | mean loops | assembly success (first / second half) | looks followed (rejected) |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        cfg.examples.join("icub-real.toml").display(),
        cfg.acting_reaches,
        cfg.acting_aligns,
        cfg.acting_assemblies,
        cfg.icub_scene
    ));
    let mut csv = Csv::new(&["way", "task", "trial", "error_mm", "success"]);
    let (mut series, mut success) = (Vec::new(), Vec::new());
    for w in ways {
        let (s, e) = acting_row(cfg, w, md, &mut csv);
        success.push((w.name.to_string(), s));
        series.push((w.name.to_string(), e));
    }
    md.push_str("\nWhy assembly trials failed:\n\n");
    for w in ways {
        let list = failure_kinds(&w.assemblies);
        md.push_str(&format!(
            "- {}: {}\n",
            w.name,
            if list.is_empty() {
                "none".to_string()
            } else {
                list.join("; ")
            }
        ));
    }
    md.push_str(
        "\nThe description misses by the body's deviations and the camera's pose error together; \
         the alignment loop corrects what it sees, so it pays in loops, not in success. \
         ![reach error over the run](acting_reach.svg)\n",
    );
    plot::lines(
        &dir.path("acting_assembly.svg"),
        "iCub fuse-box assembly on the real body, success side by side; forearm bent 3° half-way",
        "trial",
        "success (%, per tenth of the run)",
        &plot::named(&success),
        false,
    )?;
    md.push_str("![assembly success side by side](acting_assembly.svg)\n");
    plot_series(
        dir,
        "acting_reach.svg",
        "Reaching camera-seen targets on the real iCub; forearm bent 3° half-way",
        "reach",
        &series,
    )?;
    pair_acting(cfg, pair, md, &mut csv);
    dir.write("acting.csv", &csv.finish())?;
    Ok(())
}

/// The two-arm Staubli cell on real arms, three ways, an elbow encoder slipping 2° half-way.
fn pair_acting(cfg: &RealReportConfig, ways: &[PairWayRun], md: &mut String, csv: &mut Csv) {
    md.push_str(&format!(
        "\n### The two-arm Staubli cell on real arms (`{}`)\n\n\
         Both TX90L arms are that body (encoder offsets, joint origins off), driven by one links \
         schema (elbow, wrist, tcp) as the cell's imagination needs, learnt from 2,000 camera \
         observations in the cell's joint ranges, in the camera's frame for the inserter and in \
         its own base frame for the pusher (the camera's view of it, moved by its known base). \
         Half-way the elbow encoders slip 2°. {} random layouts of the built-in scene \
         `staubli-fuse-box` per way; a followed schema learns from the camera's looks at its \
         arm's links along every motion the arm ran (ten postures per motion, and each loop of \
         the TCP–fuse loops). The last two columns are each arm's \
         schema at the end of the run against the slipped arms (RMSE over the three points, \
         2,000 readings in the cell's ranges).\n\n\
         | way | success, first half | second half | pick | insertion | collisions | why the others failed | inserter's schema at the end | pusher's |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        cfg.examples.join("staubli-tx90l-real.toml").display(),
        cfg.acting_pair_assemblies
    ));
    let half = cfg.acting_pair_assemblies / 2;
    let end = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2} mm"));
    for w in ways {
        let (name, runs) = (w.name, &w.runs);
        let collided = runs
            .iter()
            .filter(|o| o.arms.as_ref().is_some_and(|a| a.collided()))
            .count();
        let why = failure_kinds(runs);
        md.push_str(&format!(
            "| {name} | {:.1} % | {:.1} % | {:.1} % | {:.1} % | {collided} | {} | {} | {} |\n",
            100.0 * rate(&runs[..half], &ok),
            100.0 * rate(&runs[half..], &ok),
            100.0 * rate(runs, &|o| o.pick),
            100.0 * rate(runs, &|o| o.insertion),
            if why.is_empty() {
                "-".to_string()
            } else {
                why.join("; ")
            },
            end(w.end_mm.0),
            end(w.end_mm.1)
        ));
        trial_rows(
            csv,
            name,
            "pair assembly",
            runs.iter().map(|o| (o.insertion_error_mm, ok(o))),
        );
    }
}
