//! Recovery after a change with looks chosen or at random
//! ([`crate::tasks::experiments::recovery_looks`]), as Markdown and CSV.

use super::{Csv, ReportDir};
use crate::error::Result;
use crate::tasks::experiments::recovery_looks::{
    RecoveryLooksConfig, RecoveryLooksResults, Stream, looks_to_recover,
};

/// "12", or "never" for a stream (or median) not under the threshold within the looks.
fn looks_cell(v: Option<usize>) -> String {
    v.map_or("never".into(), |n| n.to_string())
}

/// The median of `f` over the streams.
fn median(v: &[Stream], f: impl Fn(&Stream) -> f64) -> f64 {
    let mut x: Vec<f64> = v.iter().map(f).collect();
    x.sort_by(f64::total_cmp);
    x.get(x.len() / 2).copied().unwrap_or(f64::NAN)
}

/// One way's cells: median and worst looks to get under, streams never under, alarms, the
/// median error at the end.
fn way_cells(v: &[Stream]) -> String {
    let (med, worst, never) = looks_to_recover(v);
    let alarms: usize = v.iter().map(|s| s.detected).sum();
    let end = median(v, |s| s.error_mm.last().copied().unwrap_or(f64::NAN));
    format!(
        "{} | {} | {never} | {alarms} | {end:.2} mm",
        looks_cell(med),
        looks_cell(worst)
    )
}

/// Writes `looks_recovery.md` and `looks_recovery.csv`.
pub fn write_looks_recovery(
    cfg: &RecoveryLooksConfig,
    r: &RecoveryLooksResults,
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    let mut md = format!(
        "# Recovery after a change: looks chosen against looks at random\n\nCommand: \
         `{command}`\n\nThe real iCub and the Panda with its tool (`{}`), in the kinematic world, \
         seen through the real-body reports' camera (2° and 20 mm off, 2 mm noise per axis, \
         1 % wrong detections, 5 % dropped frames). Each body is learnt from {} looks (babbled \
         first, then chosen), and the online follower (`schema::adapt::ChainAdapter`, \
         expecting {} mm of noise) starts from that fit. Each change (those of `report world`'s \
         recovery) is then struck and followed over {} looks per stream, {} streams per change \
         and way (the same streams each way, and the same camera noise stream):\n\n\
         - **as before**: the follower without small changes (`small_changes = false`: a rigid \
         motion beyond each joint and the tool, found by the CUSUM and the gate), looks at \
         random;\n\
         - **random**: the follower with `small_changes = true`, which also weighs a link \
         turned at a joint and a slipped encoder and tests for them as they build up (a generalised likelihood ratio over the \
         looks' information in each change's numbers), looks uniform in the limits;\n\
         - **active**: the same follower, each look the one of {} candidates where it learns \
         most (`observe::active::next_look_following`);\n\
         - **told**: the follower told at the change which part changed \
         (`ChainAdapter::expect_change`), looks at random: what the looks alone allow, with no \
         detection to wait for.\n\n\
         Error: RMSE over {} fixed fresh whole-range readings against the truth, after each \
         look. Looks to recover: until that error is first under {} mm (0: it never left it; \
         never: not within the stream); a dropped frame counts as a look. Alarms: changes the \
         follower detected, summed over the streams (in \"no change\" every one is false). {} \
         worker threads, {:.0} s in all.{}\n\n\
         | body | change | at the change (median) | way | median looks | worst | never | alarms | end (median) |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        cfg.examples.display(),
        cfg.learn_looks,
        cfg.adapt.noise_mm,
        cfg.after_looks,
        cfg.streams,
        cfg.look.candidates,
        cfg.check_postures,
        cfg.under_mm,
        r.threads,
        r.wall_s,
        match cfg.board_mm {
            Some(mm) => format!(
                " **Marker board:** each look sees the effector and three markers {mm} mm along \
                 its axes (`RealBody::with_marker_board`), before and after the change; the \
                 error is judged at the effector alone."
            ),
            None => String::new(),
        }
    );
    let mut csv = Csv::new(&[
        "body",
        "change",
        "way",
        "stream",
        "at_change_mm",
        "first_under",
        "detected",
        "kept",
        "end_mm",
    ]);
    for b in &r.bodies {
        for c in &b.changes {
            let at = median(&c.ways[0].1, |s| s.error_mm[0]);
            for (way, v) in &c.ways {
                md += &format!(
                    "| {} | {} | {at:.2} mm | {} | {} |\n",
                    b.label,
                    c.change,
                    way.name(),
                    way_cells(v)
                );
                for (k, s) in v.iter().enumerate() {
                    csv.row(&[
                        b.label.into(),
                        c.change.replace(',', ";"),
                        way.name().into(),
                        k.to_string(),
                        format!("{:.4}", s.error_mm[0]),
                        s.first_under.map_or(String::new(), |n| n.to_string()),
                        s.detected.to_string(),
                        s.kept.map_or(String::new(), |p| p.to_string()),
                        format!("{:.4}", s.error_mm.last().copied().unwrap_or(f64::NAN)),
                    ]);
                }
            }
        }
    }
    md += "\n";
    for b in &r.bodies {
        md += &format!(
            "- {}: learnt from {} looks, {:.3} mm before any change; {:.1} ms to choose a look \
             after a change (the streams side by side).\n",
            b.label, b.learnt_from, b.before_mm, b.plan_ms
        );
    }
    md += "\nPer-stream figures: `looks_recovery.csv`.\n";
    dir.write("looks_recovery.md", &md)?;
    dir.write("looks_recovery.csv", &csv.finish())?;
    Ok(())
}
