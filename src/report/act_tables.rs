//! Acting reports on the iCub's right arm + torso through the shipped schema: the alignment
//! loop (Fig. 8), bump paths over obstacles (Fig. 10), two robots in one workspace (Fig. 11)
//! and the means of a reach chosen by imagination ([`crate::tasks::experiments::act`],
//! [`crate::tasks::experiments::two_robots`]) as Markdown, CSV and SVG.

use super::{Csv, ReportDir, plot};
use crate::error::Result;
use crate::tasks::align::{AlignOutcome, LoopRecord};
use crate::tasks::experiments::act::{
    ActReportConfig, Alignment, AvoidLayout, Avoidance, Planning, REST_GAIN,
};
use crate::tasks::experiments::two_robots::{self as pair, TwoRobots};
use crate::tasks::geometry::P3;

/// (x, y) of each loop's `f` (mm).
fn top_view(one: &AlignOutcome, f: fn(&LoopRecord) -> P3) -> Vec<(f64, f64)> {
    one.loops
        .iter()
        .map(|l| {
            let p = f(l);
            (p[0], p[1])
        })
        .collect()
}

/// Fig. 8's two SVGs: the distances loop by loop, the fuse and the hole from above.
fn fig8_plots(one: &AlignOutcome, want: P3, dir: &ReportDir) -> Result<()> {
    let k = |f: &dyn Fn(&LoopRecord) -> f64| -> Vec<(f64, f64)> {
        one.loops
            .iter()
            .enumerate()
            .map(|(i, l)| (i as f64, f(l)))
            .collect()
    };
    plot::lines(
        &dir.path("fig8-alignment-loop.svg"),
        "Fig. 8: alignment loop (15 mm bias, 2 mm noise)",
        "loop",
        "distance (mm)",
        &[
            ("true distance", k(&|l| l.true_distance_mm)),
            ("seen (single look)", k(&|l| l.seen_distance_mm)),
            ("seen (pooled)", k(&|l| l.pooled_distance_mm)),
            (
                "pooled + 99 % radius",
                k(&|l| l.pooled_distance_mm + l.uncertainty_mm),
            ),
        ],
        false,
    )?;
    plot::scatter(
        &dir.path("fig8-fuse-path.svg"),
        "Fig. 8: the fuse seen and true, loop by loop (top view)",
        "x (mm)",
        "y (mm)",
        &[
            ("seen fuse", top_view(one, |l| l.seen_fuse)),
            ("seen hole", top_view(one, |l| l.seen_hole)),
            ("true hole", vec![(want[0], want[1])]),
        ],
        &[("true fuse", top_view(one, |l| l.true_fuse))],
    )
}

/// Fig. 8's trial in 3D: the arm loop by loop (1 s per move), the fuse true and seen, the hole
/// and where the fuse should end.
fn fig8_view(a: &Alignment, want: P3, dir: &ReportDir) -> Result<()> {
    let (one, hole) = (&a.one, a.hole);
    let m3 = |p: &P3| [p[0] * 1e-3, p[1] * 1e-3, p[2] * 1e-3];
    let mut v8 = crate::view::View::new("Fig. 8: the alignment loop (15 mm bias, 2 mm noise)");
    let icub = v8.add_robot(&a.model, nalgebra::Isometry3::identity(), &["r_palm"])?;
    let joints = crate::view::reach::joint_indices(&a.model, &a.joints)?;
    let t: Vec<f64> = (0..one.postures.len()).map(|i| i as f64).collect();
    let q: Vec<f64> = one.postures.iter().flatten().copied().collect();
    v8.add_motion(icub, "executed", &joints, &t, &q)?;
    let lt: Vec<f64> = (0..one.loops.len()).map(|i| i as f64).collect();
    if !lt.is_empty() {
        let true_fuse: Vec<[f64; 3]> = one.loops.iter().map(|l| m3(&l.true_fuse)).collect();
        let seen_fuse: Vec<[f64; 3]> = one.loops.iter().map(|l| m3(&l.seen_fuse)).collect();
        v8.add_path(
            "fuse, true",
            crate::view::reach::TRUE_COLOUR,
            false,
            &lt,
            &true_fuse,
        )?;
        v8.add_path("fuse, seen (single look)", "#ffb347", true, &lt, &seen_fuse)?;
    }
    v8.add_goal("the hole", m3(&hole), None);
    v8.add_goal(
        "where the fuse should be (30 mm above the hole)",
        m3(&want),
        None,
    );
    v8.note(format!(
        "{} loops; the fuse ends {:.2} mm from where it should be (true)",
        one.loops.len(),
        one.true_error_mm
    ));
    v8.write_html(&dir.path("fig8.html"))
}

fn alignment_csv(a: &Alignment) -> String {
    let mut csv = Csv::new(&[
        "bias_mm",
        "bias_gradient",
        "noise_mm",
        "pooled",
        "trials",
        "rejected_layouts",
        "success",
        "converged",
        "mean_loops",
        "max_loops",
        "mean_error_mm",
        "p95_error_mm",
        "max_error_mm",
    ]);
    for r in &a.rows {
        csv.row(&[
            r.bias_mm.to_string(),
            r.gradient.to_string(),
            r.noise_mm.to_string(),
            r.pooled.to_string(),
            r.trials.to_string(),
            r.rejected.to_string(),
            format!("{:.4}", r.success),
            format!("{:.4}", r.converged),
            format!("{:.3}", r.mean_loops),
            r.max_loops.to_string(),
            format!("{:.3}", r.mean_error_mm),
            format!("{:.3}", r.p95_error_mm),
            format!("{:.3}", r.max_error_mm),
        ]);
    }
    csv.finish()
}

/// The alignment report: Fig. 8 (one trial) and the success table.
pub fn write_alignment(
    cfg: &ActReportConfig,
    a: &Alignment,
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    let (rows, one, hole) = (&a.rows, &a.one, a.hole);
    let want = [hole[0], hole[1], hole[2] + 30.0];
    fig8_plots(one, want, dir)?;
    fig8_view(a, want, dir)?;
    dir.write("alignment.csv", &alignment_csv(a))?;
    let mut md = format!(
        "# The alignment loop (Fig. 8)\n\nCommand: `{command}`\n\n\
         The iCub's right arm + torso, moved through the shipped schema, holds a fuse 40 mm \
         under the palm (a rigid grasp, fixed in the palm frame) and aligns it 30 mm above a \
         hole. Each loop looks at the fuse and the hole (seen = true + shared bias + noise) and \
         moves the hand to forward-model hand + (seen hole + approach − seen fuse). Success: \
         the TRUE fuse within 5 mm of its place. Holes uniform over x ∈ [−400, −220], \
         y ∈ [0, 130] mm on a 25 mm fuse box, kept when imagination (the schema relaxed from \
         the start) says the hand reaches over it (layouts turned down: {} over all rows); \
         starts: in-box postures; {} trials per row.\n\n\
         Bias: a shared offset of the stated size in a random direction per trial plus a \
         gradient (mm of bias per mm across the scene); noise: independent per axis and look. \
         Pooled: the hole's looks and the fuse's offset from the forward-model hand are \
         averaged while the hand stays within 10 mm, and the loop stops when the pooled seen \
         distance plus its 99 % radius is under 5 mm; single looks: the plain loop, stopping \
         on one look's seen distance.\n\n\
         | bias (mm) | gradient | noise (mm) | looks | success (true ≤ 5 mm) | converged | mean loops | max loops | mean error (mm) | p95 (mm) | max (mm) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
        rows.iter().map(|r| r.rejected).sum::<usize>(),
        cfg.trials
    );
    for r in rows {
        md += &format!(
            "| {} | {} | {} | {} | **{:.1} %** | {:.1} % | {:.2} | {} | {:.2} | {:.2} | {:.2} |\n",
            r.bias_mm,
            r.gradient,
            r.noise_mm,
            if r.pooled { "pooled" } else { "single" },
            100.0 * r.success,
            100.0 * r.converged,
            r.mean_loops,
            r.max_loops,
            r.mean_error_mm,
            r.p95_error_mm,
            r.max_error_mm
        );
    }
    md += &format!(
        "\nGoal: true error ≤ 5 mm in ≥ 99 % of 1,000 trials at 15 mm bias and 2 mm \
         noise.\n\nFig. 8 trial: {} loops, true final error {:.2} mm \
         (`fig8-alignment-loop.svg`, `fig8-fuse-path.svg`).\n",
        one.loops.len(),
        one.true_error_mm
    );
    dir.write("alignment.md", &md)?;
    Ok(())
}

/// Fig. 10: a bumped layout, side view along the path, and the same in 3D.
fn fig10(a: &Avoidance, d: &AvoidLayout, table_z: f64, dir: &ReportDir) -> Result<()> {
    let (start, goal, obstacles, plan, ex) = (d.start, d.goal, &d.obstacles, &d.plan, &d.executed);
    let len = crate::tasks::geometry::dist(start, goal);
    let along = |p: &P3| {
        (0..3)
            .map(|k| (p[k] - start[k]) * (goal[k] - start[k]))
            .sum::<f64>()
            / len
    };
    let planned: Vec<(f64, f64)> = (0..=100)
        .map(|i| {
            let p = plan.path.point(start, goal, i as f64 / 100.0);
            (along(&p), p[2])
        })
        .collect();
    let truth: Vec<(f64, f64)> = ex.true_path.iter().map(|p| (along(p), p[2])).collect();
    // Obstacle outlines: the points of a vertical slice through the path within the shape.
    let mut outline = Vec::new();
    for i in 0..=200 {
        let s = -0.1 + 1.2 * i as f64 / 200.0;
        let base = crate::tasks::geometry::lerp(start, goal, s);
        for j in 0..=80 {
            let z = table_z + j as f64;
            let p = [base[0], base[1], z];
            if obstacles.iter().any(|o| o.distance(p) <= 0.0) {
                outline.push((along(&p), z));
            }
        }
    }
    // The same in 3D: the arm moving, the planned virtual target and the obstacles.
    let record = ex.trajectory.to_file(
        &a.body,
        None,
        Some("the learnt schema".into()),
        &[("r_palm".to_string(), goal)],
    );
    let bump = plan.path.legs[0].bump_mm;
    let mut v10 = crate::view::reach::view(
        &a.model,
        &record,
        &format!("Fig. 10: a bump path ({bump:.0} mm) over the obstacles"),
    )?;
    // Where the virtual target was at each sample: the time base as `avoid::execute` reads it.
    let t: Vec<f64> = ex.trajectory.t.clone();
    let duration = a.relax.time_base.duration();
    let planned_m: Vec<[f64; 3]> = t
        .iter()
        .map(|ti| {
            let xi = if duration.is_finite() && duration > 0.0 {
                a.relax.time_base.xi(ti.min(duration))
            } else {
                1.0
            };
            let p = plan.path.point(start, goal, xi);
            [p[0] * 1e-3, p[1] * 1e-3, p[2] * 1e-3]
        })
        .collect();
    v10.add_path("planned virtual target", "#c3a6ff", true, &t, &planned_m)?;
    for (i, o) in obstacles.iter().enumerate() {
        v10.add_shape(&format!("obstacle {}", i + 1), "#8a5a44", o);
    }
    v10.write_html(&dir.path("fig10.html"))?;
    plot::scatter(
        &dir.path("fig10-bump-path.svg"),
        &format!("Fig. 10: bump path ({bump:.0} mm) over the obstacles, side view"),
        "along the way (mm)",
        "z (mm)",
        &[("obstacle (slice)", outline)],
        &[("planned virtual target", planned), ("true palm", truth)],
    )
}

fn avoidance_csv(a: &Avoidance) -> String {
    let mut csv = Csv::new(&[
        "layout",
        "bump_mm",
        "planned_clearance_mm",
        "true_clearance_mm",
        "tracking_error_mm",
        "final_error_mm",
    ]);
    for (i, d) in a.layouts.iter().enumerate() {
        if let Some(d) = d {
            csv.row(&[
                i.to_string(),
                format!("{:.2}", d.plan.path.legs[0].bump_mm),
                format!("{:.3}", d.plan.clearance_mm),
                format!("{:.3}", d.executed.true_clearance_mm),
                format!("{:.3}", d.executed.tracking_error_mm),
                format!("{:.3}", d.executed.final_error_mm),
            ]);
        }
    }
    csv.finish()
}

/// Bump paths over obstacles (Fig. 10) and the Monte-Carlo count of collisions.
pub fn write_avoidance(
    cfg: &ActReportConfig,
    a: &Avoidance,
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    // Fig. 10: the first bumped layout.
    if let Some(d) = a
        .layouts
        .iter()
        .flatten()
        .find(|d| d.plan.path.legs[0].bump_mm > 0.0)
    {
        fig10(a, d, cfg.table_z_mm, dir)?;
    }
    dir.write("obstacles.csv", &avoidance_csv(a))?;
    let (s, params, replan) = (&a.summary, &a.params, &a.replan);
    let md = format!(
        "# Virtual trajectories over obstacles (Fig. 10)\n\nCommand: `{command}`\n\n\
         The iCub's right palm moves, through the shipped schema, between two reachable points \
         (palms of random in-box postures) 30–60 mm above the table, more than 180 mm apart, \
         past 1–2 random obstacles (boxes, spheres, upright cylinders, 20–50 mm tall) placed \
         near the middle of the straight line. The path generator keeps the palm {:.0} mm \
         (hand radius) + {:.0} mm (margin) from every obstacle: straight if that clears, else \
         the lowest bump (up to {:.0} mm) peaking over the blocking obstacles. Imagination \
         runs the motion on the schema first: the reach with restarts gives the goal posture, \
         which weakly pulls the joints during the tracking (rest-posture field, gain {REST_GAIN}); \
         the palm tracks the moving virtual target ({} steps); if the imagined palm comes \
         within {} mm (beyond the hand radius) of an obstacle the path is \
         re-planned with a {} mm wider margin (up to {} times); a layout whose imagined motion \
         does not arrive has no path. The executed motion is the same joint trajectory judged \
         on the TRUE body (exact kinematics of every posture; certified segment distances).\n\n\
         | layouts drawn | with a path | bumped | re-planned | collisions (true palm) | min true clearance | min imagined clearance | mean bump | max tracking error | mean final error |\n\
         |---|---|---|---|---|---|---|---|---|---|\n\
         | {} | {} | {} | {} | **{}** | {:.2} mm | {:.2} mm | {:.1} mm | {:.2} mm | {:.2} mm |\n\n\
         Clearances are beyond the hand's radius; tracking error: the true palm's largest \
         distance from the moving virtual target. Goal: zero collisions over 1,000 \
         layouts where a bump path exists; the minimum clearance reported.\n",
        params.hand_radius_mm,
        params.margin_mm,
        params.max_bump_mm,
        a.relax.steps,
        replan.clearance_mm,
        replan.widen_mm,
        replan.max_replans,
        s.layouts,
        s.with_path,
        s.with_path - s.straight,
        s.replanned,
        s.collisions,
        s.min_true_clearance_mm,
        s.min_model_clearance_mm,
        s.mean_bump_mm,
        s.max_tracking_error_mm,
        s.mean_final_error_mm
    );
    dir.write("obstacles.md", &md)?;
    Ok(())
}

/// Fig. 11: the first pair that would collide; TCP paths (top view) and clearance over time.
fn fig11(r: &TwoRobots, f: &pair::Fig11, dir: &ReportDir) -> Result<()> {
    let o = &f.outcome;
    crate::view::two_robots::view(
        &format!("Fig. 11: two TX90L, re-planned: {}", o.plan),
        &r.model,
        [&r.robots.0, &r.robots.1],
        [&o.motions.0, &o.motions.1],
        Some([&f.imagined.0, &f.imagined.1]),
    )?
    .write_html(&dir.path("fig11.html"))?;
    plot::scatter(
        &dir.path("fig11-anticipated-paths.svg"),
        "Fig. 11: anticipated TCP paths of two TX90L (top view), predicted collision",
        "x (mm)",
        "y (mm)",
        &[("predicted collision (A's TCP then)", vec![f.hit])],
        &[
            ("robot A (imagined)", f.tcp_paths.0.clone()),
            ("robot B (imagined)", f.tcp_paths.1.clone()),
        ],
    )?;
    let [together_imagined, together, replanned] = &f.clearance;
    plot::lines(
        &dir.path("fig11-clearance.svg"),
        &format!("Fig. 11: link clearance over time; re-planned: {}", o.plan),
        "t (s)",
        "closest link distance (mm)",
        &[
            ("together, imagined", together_imagined.clone()),
            ("together, executed", together.clone()),
            ("re-planned, executed", replanned.clone()),
        ],
        false,
    )
}

fn two_robots_csv(r: &TwoRobots) -> String {
    let mut csv = Csv::new(&[
        "pair",
        "predicted_mm",
        "executed_mm",
        "predicted_collision",
        "executed_collision",
        "plan",
        "replanned_executed_mm",
    ]);
    for (k, (_, _, o)) in r.outcomes.iter().enumerate() {
        csv.row(&[
            k.to_string(),
            format!("{:.2}", o.predicted_mm),
            format!("{:.2}", o.executed_mm),
            o.predicted_collision.to_string(),
            o.executed_collision.to_string(),
            o.plan.label().to_string(),
            format!("{:.2}", o.replanned_executed_mm),
        ]);
    }
    csv.finish()
}

/// `k v, k v, …` of counted labels.
pub fn counts(c: &[(String, usize)]) -> String {
    c.iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Two TX90L arms in one workspace (Fig. 11): two-robots.{md,csv}, fig11*.
pub fn write_two_robots(r: &TwoRobots, dir: &ReportDir, command: &str) -> Result<()> {
    use crate::tasks::two_robots::TX90_RADII_MM;
    dir.write("two-robots.csv", &two_robots_csv(r))?;
    if let Some(f) = &r.fig11 {
        fig11(r, f, dir)?;
    }
    let (tau, dt, calib, s) = (pair::TAU_S, pair::DT_S, pair::CALIBRATION, &r.summary);
    let mut md = format!(
        "# Two robots in one workspace (Fig. 11)\n\nCommand: `{command}`\n\n\
         Two Staubli TX90L arms, bases 1.3 m apart facing each other, reach random goals in \
         their shared workspace (the TCP in x ∈ [450, 850], y ∈ [−300, 300], z ∈ [300, 800] mm \
         of each base; goals are TCP positions of random postures, so reachable) at the same \
         time, τ = {tau} s. Links are capsules (radii {:?} mm: column, upper arm, forearm, hand \
         + tool). Imagination relaxes each arm's links schema (elbow, wrist, TCP; RMSE {:.2} mm, \
         max {:.2} mm on 20,000 fresh postures of its whole training ranges) and checks the \
         anticipated links every {dt} s. A collision is predicted when the closest approach is \
         under the safety margin: twice the schema's largest link error along {calib} \
         calibration motions of this cell (separate goals; largest error {:.1} mm, margin \
         {:.1} mm). A predicted collision \
         is re-planned by waiting: A first, else B first, else B stays. Executed: the same \
         joint trajectories on the true bodies.\n\n\
         | pairs | collide if run at once (executed) | predicted | missed (false negatives) | false positives | false-positive rate | collisions after re-planning |\n\
         |---|---|---|---|---|---|---|\n\
         | {} | {} | {} | **{}** | {} | {:.1} % | **{}** |\n\nPlans kept: ",
        TX90_RADII_MM,
        s.link_rmse_mm,
        s.link_max_mm,
        s.calibration_max_mm,
        s.safety_mm,
        s.pairs,
        s.executed_collisions,
        s.predicted_collisions,
        s.false_negatives,
        s.false_positives,
        100.0 * s.false_positive_rate,
        s.collisions_after_replanning
    );
    md += &counts(&s.plans);
    md += ".\n\nGoal: no false negatives over 1,000 random pairs of goals; the \
           false-positive rate reported.\n";
    dir.write("two-robots.md", &md)?;
    Ok(())
}

/// Each goal's plan per knowledge, and the exact kinematics' goals grouped by the means chosen
/// (top view: y, x).
fn planner_csv(p: &Planning) -> (String, Vec<(String, plot::Points)>) {
    let mut csv = Csv::new(&[
        "knowledge",
        "x_mm",
        "y_mm",
        "z_mm",
        "chosen",
        "tried",
        "true_error_mm",
    ]);
    let mut sets: Vec<(String, plot::Points)> = Vec::new();
    for (row, out) in &p.rows {
        let name = row.knowledge.as_str();
        for (g, (c, n, e)) in p.goals.iter().zip(out) {
            csv.row(&[
                name.to_string(),
                format!("{:.1}", g[0]),
                format!("{:.1}", g[1]),
                format!("{:.1}", g[2]),
                c.clone().unwrap_or_else(|| "none".into()),
                n.to_string(),
                e.map(|v| format!("{v:.3}")).unwrap_or_default(),
            ]);
        }
        if name == "exact kinematics" {
            for (g, (c, _, _)) in p.goals.iter().zip(out) {
                let label = c.clone().unwrap_or_else(|| "none".into());
                match sets.iter_mut().find(|s| s.0 == label) {
                    Some(s) => s.1.push((g[1], g[0])),
                    None => sets.push((label, vec![(g[1], g[0])])),
                }
            }
        }
    }
    (csv.finish(), sets)
}

/// The means of a reach chosen by imagination: planner.{md,csv,svg}.
pub fn write_planner(p: &Planning, dir: &ReportDir, command: &str) -> Result<()> {
    let (csv, sets) = planner_csv(p);
    dir.write("planner.csv", &csv)?;
    plot::scatter(
        &dir.path("planner.svg"),
        "Means chosen by imagination (exact kinematics), top view",
        "y (mm, the robot's right +)",
        "x (mm, forward −)",
        &plot::named(&sets),
        &[],
    )?;
    let (lo, hi, goals) = (p.lo, p.hi, p.goals.len());
    let mut md = format!(
        "# Choosing the means of a reach by imagination\n\nCommand: `{command}`\n\n\
         {goals} goals drawn uniformly in x ∈ [{}, {}], y ∈ [{}, {}], z ∈ [{}, {}] mm (the \
         iCub's root frame). Each is imagined with the means in turn — the right arm, the left \
         arm (torso frozen), each with the torso recruited, then (with a body model trusted \
         everywhere) a stick \
         held in both hands, its tip 200 mm past the right palm, its map learnt by practice — \
         and the first that reaches it in the body model with every hand inside the volume its \
         schema was learnt in is chosen (10 imagined restarts per means). The true error is the \
         distance from the goal to where the chosen means truly ends (the true body at the \
         imagined posture; for the stick, the real stick's tip from the true hands).\n\n\
         | knowledge | chosen | true RMSE | true max | chosen but > 5 mm off |\n|---|---|---|---|---|\n",
        lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]
    );
    for (r, _) in &p.rows {
        md += &format!(
            "| {} | {} | {:.2} mm | {:.2} mm | {} |\n",
            r.knowledge,
            counts(&r.chosen),
            r.rmse_mm,
            r.max_mm,
            r.false_accepts
        );
    }
    md += if p.learnt_in_box {
        "\nThe learnt schema declines what lies outside the volume it was learnt in (its \
         extrapolation there is not trusted), which is most of this box; the stick is not \
         offered with it because holding the stick puts the hands 380 mm apart, outside that \
         volume. `planner.svg`: the means chosen per goal with the exact kinematics.\n"
    } else {
        "\nThe learnt schema was learnt over the whole joint range, so it is trusted everywhere \
         and holds the stick too. `planner.svg`: the means chosen per goal with the exact \
         kinematics.\n"
    };
    dir.write("planner.md", &md)?;
    Ok(())
}
