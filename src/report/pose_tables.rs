//! Pose goals' figures ([`crate::tasks::experiments::pose`]): full-pose and one-axis success
//! and µs per reach, as Markdown and JSON.

use super::ReportDir;
use crate::error::Result;
use crate::tasks::experiments::pose::{LEVER_M, PoseRow};

/// Writes `pose.md` and `pose.json`; `threads`: the cores the batches ran on.
pub fn write_pose(rows: &[PoseRow], threads: usize, dir: &ReportDir, command: &str) -> Result<()> {
    let (lever, n) = (LEVER_M, rows.first().map_or(0, |r| r.goals));
    let mut md = format!(
        "# Pose goals\n\nCommand: `{command}`\n\nA pose goal pulls the hand point and markers \
         {:.0} mm along its frame's axes (full pose: the x and y markers; one axis: that axis's \
         marker alone), carried to the joints by their Jacobians, with no matrix inversion \
         (`pmp::orientation`). Each row has {n} goals: the description's hand poses at random \
         in-limit postures. Success: the true hand within 1 mm and 1°. Timing: one reach at a \
         time on one thread (median, p90), and the whole batch on all {} cores (wall time per \
         goal). Up to 20 imagined restarts from seeded random postures.\n\n\
         | body | goal | success | mean error | median | p90 | batch | mean restarts | median steps (no restart) | µs per step |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
        lever * 1e3,
        threads
    );
    for r in rows {
        md += &format!(
            "| {} | {} | **{:.1} %** | {:.3} mm, {:.3}° | {:.0} µs | {:.0} µs | {:.0} µs | {:.2} | {} | {:.1} |\n",
            r.body,
            r.goal,
            100.0 * r.success,
            r.mean_mm,
            r.mean_deg,
            r.median_us,
            r.p90_us,
            r.batch_us,
            r.mean_restarts,
            r.median_steps,
            r.us_per_step
        );
    }
    md += "\nTRAC-IK beside the body, in one run on one pinned core and at its own precision: \
           `bodyschema report pose-precision` ([pose_precision.md](../pose-precision/pose_precision.md)).\n";
    dir.write("pose.md", &md)?;
    dir.write(
        "pose.json",
        &serde_json::to_string_pretty(&rows).expect("rows serialise"),
    )?;
    Ok(())
}
