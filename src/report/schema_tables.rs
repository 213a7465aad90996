//! The paper's Tables 1–2 and Fig. 4 (learning the body schema,
//! [`crate::tasks::experiments::schema`]) as Markdown, CSV, JSON and SVG, with the best draw's
//! schema.

use super::{Csv, ReportDir, plot};
use crate::error::Result;
use crate::schema::train::EpochRecord;
use crate::tasks::experiments::schema::{DrawResult, SchemaReportConfig, Table1, Table2};

fn header(title: &str, cfg: &SchemaReportConfig, command: &str) -> Result<String> {
    Ok(format!(
        "# {title}\n\nRegenerate: `{command}`\n\nRobot `{}`, chain `{}`, point `{}`; babbling box (mm, root frame) {}; joint ranges (deg) {}; pool {} samples (seed {}); network {}-{}-{} {} hidden, linear output; training parameters `{}`.\n\nRMSE is the root mean square of the Euclidean error of the point (mm); std is the standard deviation of that error. The per-coordinate RMSE (MATLAB's `mse` convention, which the paper probably used) is RMSE/√3. The paper's \"std\" is larger than its RMSE, which no standard deviation of an error norm can be (RMSE² = mean² + std²), so it measures something the paper does not define; compare RMSEs.\n\n",
        cfg.robot,
        cfg.chain,
        cfg.point,
        cfg.box_mm
            .map_or("none (whole joint range)".to_string(), |b| format!(
                "x [{}, {}], y [{}, {}], z [{}, {}]",
                b[0], b[1], b[2], b[3], b[4], b[5]
            )),
        cfg.ranges_deg.as_deref().unwrap_or("the joint limits"),
        cfg.pool,
        cfg.babble_seed,
        cfg.chain()?.dof(),
        cfg.hidden
            .iter()
            .map(|h| h.to_string())
            .collect::<Vec<_>>()
            .join("-"),
        3,
        cfg.activations
            .iter()
            .map(|a| a.name())
            .collect::<Vec<_>>()
            .join(","),
        serde_json::to_string(&cfg.params).expect("json"),
    ))
}

/// Table 1 and Fig. 4: writes `table1.md`, `table1.csv`, `table1.json`, `fig4_curves.svg`,
/// `fig4_regression.svg`, and the best draw's schema as `best.safetensors`.
pub fn write_table1(
    cfg: &SchemaReportConfig,
    t: &Table1,
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    if !t.draws.is_empty() {
        plot::regression(
            &dir.path("fig4_regression.svg"),
            &format!("Fig. 4b: {} x on the test set, draw 1 (mm)", cfg.point),
            "x (mm)",
            &t.regression,
        )?;
    }
    let series =
        |f: fn(&EpochRecord) -> f64| t.curves.iter().map(|r| (r.epoch as f64, f(r))).collect();
    plot::lines(
        &dir.path("fig4_curves.svg"),
        "Fig. 4a: RMSE per epoch, draw 1",
        "epoch",
        "RMSE (mm)",
        &[
            ("training", series(|r| r.train_rmse_mm)),
            ("validation", series(|r| r.val_rmse_mm)),
            ("test", series(|r| r.test_rmse_mm)),
        ],
        true,
    )?;
    if let Some(s) = &t.best {
        s.save(&dir.path("best.safetensors"))?;
    }
    let results = &t.draws;
    let mut csv = Csv::new(&[
        "draw",
        "train_rmse_mm",
        "train_std_mm",
        "val_rmse_mm",
        "val_std_mm",
        "test_rmse_mm",
        "test_std_mm",
        "fresh_rmse_mm",
        "fresh_max_mm",
        "epochs",
        "seconds",
        "jtj_gflops",
    ]);
    let mut md = header(
        &format!(
            "Table 1: learning the body schema, {} random draws",
            cfg.draws
        ),
        cfg,
        command,
    )?;
    md.push_str("| draw | train RMSE | train std | val RMSE | val std | test RMSE | test std | fresh-body RMSE | fresh max | epochs | time (s) | JᵀJ GFLOP/s |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in results {
        let g = r
            .mean_curvature_gflops
            .map_or("-".into(), |g| format!("{g:.0}"));
        md.push_str(&format!(
            "| {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.3} | {} | {:.0} | {g} |\n",
            r.draw, r.train.rmse_mm, r.train.std_mm, r.val.rmse_mm, r.val.std_mm, r.test.rmse_mm,
            r.test.std_mm, r.fresh.rmse_mm, r.fresh.max_mm, r.epochs, r.seconds
        ));
        csv.row(&[
            r.draw.to_string(),
            r.train.rmse_mm.to_string(),
            r.train.std_mm.to_string(),
            r.val.rmse_mm.to_string(),
            r.val.std_mm.to_string(),
            r.test.rmse_mm.to_string(),
            r.test.std_mm.to_string(),
            r.fresh.rmse_mm.to_string(),
            r.fresh.max_mm.to_string(),
            r.epochs.to_string(),
            r.seconds.to_string(),
            r.mean_curvature_gflops
                .map_or(String::new(), |g| g.to_string()),
        ]);
    }
    md.push_str(&table1_means(cfg, results));
    dir.write("table1.md", &md)?;
    dir.write("table1.csv", &csv.finish())?;
    dir.write(
        "table1.json",
        &serde_json::to_string_pretty(results).expect("json"),
    )?;
    Ok(())
}

/// Table 1's mean row, the paper's row, and the closing notes.
fn table1_means(cfg: &SchemaReportConfig, results: &[DrawResult]) -> String {
    let mean =
        |f: fn(&DrawResult) -> f64| results.iter().map(f).sum::<f64>() / results.len() as f64;
    let mut md = format!(
        "| **mean** | **{:.4}** | {:.4} | **{:.4}** | {:.4} | **{:.4}** | {:.4} | **{:.4}** | | | {:.0} | |\n",
        mean(|r| r.train.rmse_mm),
        mean(|r| r.train.std_mm),
        mean(|r| r.val.rmse_mm),
        mean(|r| r.val.std_mm),
        mean(|r| r.test.rmse_mm),
        mean(|r| r.test.std_mm),
        mean(|r| r.fresh.rmse_mm),
        mean(|r| r.seconds),
    );
    if let Some(p) = cfg.paper.table1 {
        md.push_str(&format!(
            "| paper (mean of 5) | {} | {} | {} | {} | {} | {} | | | | | |\n",
            p[0].0, p[0].1, p[2].0, p[2].1, p[1].0, p[1].1
        ));
    }
    md.push_str(&format!(
        "\nPer-coordinate test RMSE (mean of draws): {:.4} mm. Paper: {}.\n\nFig. 4: `fig4_curves.svg` (error per epoch, draw 1), `fig4_regression.svg` (network against target x on the test set of draw 1). The schema of the draw with the lowest validation error is `best.safetensors`.\n",
        mean(|r| r.test.rmse_per_coordinate_mm),
        cfg.paper.note
    ));
    md
}

/// Table 2: writes `table2.md` and `table2.csv`.
pub fn write_table2(
    cfg: &SchemaReportConfig,
    t: &Table2,
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    let mut md = header(
        "Table 2: training RMSE against training-set size",
        cfg,
        command,
    )?;
    md.push_str(
        "The chain-schema columns: a kinematic-chain schema (`bodyschema train`'s default) learnt \
         from the first n samples of the same pool (all of them, no split), scored on 20,000 fresh \
         postures in the box and over the whole joint range.\n\n",
    );
    md.push_str("| training samples | train RMSE | val RMSE | test RMSE | fresh-body RMSE | epochs | time (s) | paper train RMSE | chain schema, fresh in the box | chain schema, whole joint range | chain time (s) |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    let mut csv = Csv::new(&[
        "train_samples",
        "train_rmse_mm",
        "val_rmse_mm",
        "test_rmse_mm",
        "fresh_rmse_mm",
        "epochs",
        "seconds",
        "paper_train_rmse_mm",
        "chain_fresh_rmse_mm",
        "chain_whole_range_rmse_mm",
        "chain_seconds",
    ]);
    for (r, c) in t.draws.iter().zip(&t.chains) {
        let paper = cfg
            .paper
            .table2
            .iter()
            .find(|(n, _)| *n == r.train_size)
            .map_or("-".to_string(), |(_, v)| v.to_string());
        md.push_str(&format!(
            "| {} | {:.4} | {:.4} | {:.4} | {:.4} | {} | {:.0} | {paper} | {:.1e} | {:.1e} | {:.1} |\n",
            r.train_size,
            r.train.rmse_mm,
            r.val.rmse_mm,
            r.test.rmse_mm,
            r.fresh.rmse_mm,
            r.epochs,
            r.seconds,
            c.in_box_mm,
            c.whole_range_mm,
            c.seconds
        ));
        csv.row(&[
            r.train_size.to_string(),
            r.train.rmse_mm.to_string(),
            r.val.rmse_mm.to_string(),
            r.test.rmse_mm.to_string(),
            r.fresh.rmse_mm.to_string(),
            r.epochs.to_string(),
            r.seconds.to_string(),
            paper,
            c.in_box_mm.to_string(),
            c.whole_range_mm.to_string(),
            c.seconds.to_string(),
        ]);
    }
    dir.write("table2.md", &md)?;
    dir.write("table2.csv", &csv.finish())?;
    Ok(())
}
