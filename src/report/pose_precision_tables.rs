//! Pose goals at TRAC-IK's precision ([`crate::tasks::experiments::pose_precision`]), as
//! Markdown and JSON.

use super::ReportDir;
use crate::error::Result;
use crate::tasks::experiments::pose_precision::{LOOSE, PrecisionResult, TIGHT};

/// Writes `pose_precision.md` and `pose_precision.json`.
pub fn write_pose_precision(r: &PrecisionResult, dir: &ReportDir, command: &str) -> Result<()> {
    let n = r.rows.first().map_or(0, |x| x.goals);
    let mut md = format!(
        "# Pose goals at TRAC-IK's precision\n\nCommand: `{command}`\n\n\
         {n} full-pose goals per robot: the description's hand poses at seeded uniform in-limit \
         postures. Both solvers start from the body's start posture and are judged by the \
         description's forward kinematics of the joints they return; a posture outside the \
         limits counts as a failure. Loose: within {} mm and {}°; tight: within {} mm and {}°. \
         Goal by goal, alternated: bodyschema's `Body::reach_pose` (its per-goal `time_s`: the \
         relaxation, its polish and any restarts), then TRAC-IK (pytracik, Speed, 5 ms, eps \
         1e-5; the time of its one `ik` call), both on one pinned core. The body's default pose \
         tolerance is 1e-5 m and 1e-5 rad. Batch: all goals in one `reach_pose` on {} cores, \
         wall time per goal.\n\n\
         | robot | solver | loose | tight | median | mean | out of limits | batch |\n\
         |---|---|---|---|---|---|---|---|\n",
        LOOSE.0, LOOSE.1, TIGHT.0, TIGHT.1, r.threads
    );
    for x in &r.rows {
        md += &format!(
            "| {} | {} | {:.1} % | **{:.1} %** | {:.0} µs | {:.0} µs | {} | {} |\n",
            x.robot,
            x.solver,
            100.0 * x.loose,
            100.0 * x.tight,
            x.median_us,
            x.mean_us,
            x.out_of_limits,
            x.batch_us.map_or("—".into(), |b| format!("{b:.0} µs"))
        );
    }
    let ratios: Vec<String> = r
        .rows
        .chunks(2)
        .filter(|p| p.len() == 2)
        .map(|p| {
            format!(
                "{} {:.2}× (mean {:.2}×)",
                p[0].robot,
                p[0].median_us / p[1].median_us,
                p[0].mean_us / p[1].mean_us
            )
        })
        .collect();
    if !ratios.is_empty() {
        md += &format!(
            "\nbodyschema's median time over TRAC-IK's, in this run: {}. Compare times within a \
             run only: both ran on one core of a machine other work shares, goal by goal in \
             turn, so both met the same load. TRAC-IK's 5 ms timeout is wall time, so on a \
             loaded machine it also gives up sooner than on a quiet one.\n",
            ratios.join("; ")
        );
    }
    if !r.model_gap.is_empty() {
        md += "\nBoth solvers see one robot: the largest gap between TRAC-IK's model (KDL from \
               the URDF) and the description at the goals' postures:\n\n";
        for (robot, mm, deg) in &r.model_gap {
            md += &format!("- {robot}: {mm:.1e} mm, {deg:.1e}°\n");
        }
    }
    md += &learnt_table(r);
    md += &paths_table(r);
    md += &lines_table(r);
    dir.write("pose_precision.md", &md)?;
    dir.write(
        "pose_precision.json",
        &serde_json::to_string_pretty(r).expect("results serialise"),
    )?;
    Ok(())
}

/// The learnt chain schema's rows beside the exact body's: success by the description, and the
/// median time over the exact body's.
fn learnt_table(r: &PrecisionResult) -> String {
    if r.learnt.is_empty() {
        return String::new();
    }
    let mut md = format!(
        "\n## On a learnt chain schema\n\nThe same goals, one at a time on the pinned core, \
         reached by the body with a kinematic-chain schema fitted to {} babbled samples of the \
         description with {} mm of noise on each coordinate (its hand's markers among the \
         points). Loose and tight are judged by the description, so they hold the schema's own \
         error; in the model: the goals reached within the pose tolerance by the schema \
         itself.\n\n\
         | robot | loose | tight | in the model | median | learnt over exact |\n\
         |---|---|---|---|---|---|\n",
        r.learnt_from.0, r.learnt_from.1
    );
    for l in &r.learnt {
        let exact = r
            .rows
            .iter()
            .find(|x| x.robot == l.robot && x.solver == "bodyschema");
        md += &format!(
            "| {} | {:.1} % | {:.1} % | {:.1} % | {:.0} µs | {} |\n",
            l.robot,
            100.0 * l.loose,
            100.0 * l.tight,
            100.0 * l.in_model.unwrap_or(f64::NAN),
            l.median_us,
            exact.map_or("—".into(), |e| format!(
                "{:.2}×",
                l.median_us / e.median_us
            ))
        );
    }
    md
}

/// The paths' rows: followed share, complete paths, branch changes, the largest joint motion
/// per mm and the median step time.
fn paths_table(r: &PrecisionResult) -> String {
    let Some(first) = r.paths.first() else {
        return String::new();
    };
    let goals: usize = r
        .paths
        .iter()
        .filter(|p| p.robot == first.robot && p.solver == first.solver)
        .map(|p| p.goals)
        .sum();
    let mut md = format!(
        "\n## Along paths: no flips\n\n{} paths per robot ({goals} goals on the first robot): \
         the description's hand poses along a straight joint-space segment of {} rad from a \
         seeded posture within the limits (1 % of each range in from them), sampled so the hand moves at most {} \
         mm between goals; a continuous solution exists. bodyschema follows each with \
         `Body::reach_pose_path` (each goal from the last one's posture, no restart: polished \
         from it, or relaxed then polished where the polish alone falls short; it ends a path \
         where a goal is not reached or only by a jump, and says so). TRAC-IK is seeded \
         with its previous answer. A step changes branch when a joint moves more than {}× the \
         least joint motion the step requires (the least-norm solve at the previous posture) \
         plus {:.1}°. With a rest posture: the arm held toward the middle of its ranges within its null space (`Body::set_pose_rest`). Followed: within {} mm and {}° by the description and on the branch (loose: within {} mm and \
         {}°).\n\n\
         No answer: TRAC-IK found none within its timeout, or answered outside the limits; \
         for bodyschema, the goals past a break.\n\n\
         | robot | solver | followed | loose | complete paths | branch changes | no answer | said \
         broken | largest joint motion | median step |\n|---|---|---|---|---|---|---|---|---|---|\n",
        first.paths,
        r.path_config.span_rad,
        r.path_config.step_mm,
        crate::body::BRANCH_FACTOR,
        crate::body::BRANCH_FLOOR_RAD.to_degrees(),
        TIGHT.0,
        TIGHT.1,
        LOOSE.0,
        LOOSE.1
    );
    md += &path_rows(&r.paths);
    md
}

/// The table rows of `rows` (paths or lines).
fn path_rows(rows: &[crate::tasks::experiments::pose_paths::PathRow]) -> String {
    let mut md = String::new();
    for p in rows {
        md += &format!(
            "| {} | {} | {:.1} % | {:.1} % | {} of {} | {} | {} | {} | {:.2}°/mm | {:.0} µs |\n",
            p.robot,
            p.solver,
            100.0 * p.followed,
            100.0 * p.followed_loose,
            p.complete,
            p.paths,
            p.branch_changes,
            p.no_answer,
            if p.solver.starts_with("bodyschema") {
                p.said_broken.to_string()
            } else {
                "—".into()
            },
            p.max_deg_per_mm,
            p.median_us
        );
    }
    md
}

/// The straight lines' rows, after the same rules as the paths'.
fn lines_table(r: &PrecisionResult) -> String {
    if r.lines.is_empty() {
        return String::new();
    }
    format!(
        "\n## Along straight lines\n\n{} lines per robot: the hand's pose at a seeded posture \
         within the limits, carried {} mm along a seeded direction in steps of at most {} mm, \
         its orientation held. A line may leave the reachable set or meet a singular posture, \
         where a continuous solution ends; bodyschema then stops and says so, where a solver \
         that carries on must jump. Judged by the paths' rules.\n\n\
         | robot | solver | followed | loose | complete lines | branch changes | no answer | \
         said broken | largest joint motion | median step |\n\
         |---|---|---|---|---|---|---|---|---|---|\n{}",
        r.path_config.lines,
        r.path_config.line_mm,
        r.path_config.step_mm,
        path_rows(&r.lines)
    )
}
