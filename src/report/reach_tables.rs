//! Reaching reports (SPEC §7): Table 3, the whole joint range, the timing table, Figs. 5 and 7
//! ([`crate::tasks::experiments::reach`]) as Markdown, CSV and SVG.

use super::{Csv, ReportDir, plot};
use crate::error::{Error, Result};
use crate::pmp::{PmpNetwork, Trajectory};
use crate::schema::Schema;
use crate::tasks::experiments::reach::{ReachReportConfig, ReachStats, Table3};
use crate::tasks::experiments::reach_figures::{Fig5abc, Fig5d, Fig7, IcubFigures};

fn fmt_stats_row(s: &ReachStats) -> String {
    format!(
        "| {} | {} | {} | {:.3} | {:.3} | {:.2} / {:.2} / {:.2} | {:.3} | {:.2} | {:.1} | {:.2} % | {:.2} % | {} | {:.1} | {:.1} | {:.0} |",
        s.set,
        s.body,
        s.targets,
        s.rmse_mm,
        s.std_mm,
        s.rmse_axis_mm[0],
        s.rmse_axis_mm[1],
        s.rmse_axis_mm[2],
        s.median_mm,
        s.p99_mm,
        s.max_mm,
        100.0 * s.within_1mm,
        100.0 * s.reached_model,
        s.restarts_total,
        s.mean_steps,
        s.median_us_1thread,
        s.reaches_per_s
    )
}

fn stats_csv(stats: &[ReachStats]) -> String {
    let mut csv = Csv::new(&[
        "set",
        "body",
        "targets",
        "rmse_mm",
        "std_mm",
        "rmse_x_mm",
        "rmse_y_mm",
        "rmse_z_mm",
        "median_mm",
        "p99_mm",
        "max_mm",
        "within_1mm",
        "reached_model",
        "restarts",
        "mean_steps",
        "median_us_1thread",
        "p90_us_1thread",
        "reaches_per_s",
    ]);
    for s in stats {
        csv.row(&[
            s.set.clone(),
            s.body.clone(),
            s.targets.to_string(),
            format!("{:.4}", s.rmse_mm),
            format!("{:.4}", s.std_mm),
            format!("{:.4}", s.rmse_axis_mm[0]),
            format!("{:.4}", s.rmse_axis_mm[1]),
            format!("{:.4}", s.rmse_axis_mm[2]),
            format!("{:.4}", s.median_mm),
            format!("{:.4}", s.p99_mm),
            format!("{:.3}", s.max_mm),
            format!("{:.5}", s.within_1mm),
            format!("{:.5}", s.reached_model),
            s.restarts_total.to_string(),
            format!("{:.2}", s.mean_steps),
            format!("{:.2}", s.median_us_1thread),
            format!("{:.2}", s.p90_us_1thread),
            format!("{:.0}", s.reaches_per_s),
        ]);
    }
    csv.finish()
}

/// The opening of table3.md: what was reached, how, and the table.
fn table3_head(cfg: &ReachReportConfig, schema: &Schema, t: &Table3, command: &str) -> String {
    let b = cfg.box_mm;
    let mut md = format!(
        "# Reaching with the learnt body schema: Table 3, the whole joint range, timing\n\n\
         Regenerate: `{command}`\n\n\
         Robot `{}`, point `{}`, schema `{}` ({}). Targets are reachable \
         by construction: the true forward kinematics of random in-limit postures (seeded), kept \
         when the point lies in the box x [{:.0}, {:.0}], y [{:.0}, {:.0}], z [{:.0}, {:.0}] mm \
         (the paper's workspace volume, {:.0} × {:.0} × {:.0} mm) or anywhere (whole joint range). \
         Every reach starts from the same posture ({} deg; for the iCub DARWIN's initial posture, \
         for an industrial arm the babbled posture nearest the box centre), relaxes with a minimum-jerk virtual \
         target in {} steps and an equilibrium phase, and may run up to {} imagined restarts \
         (seeded start postures: for the learnt schema, postures where it was learnt ({}); \
         for the exact body, anywhere in the limits) while the body model \
         says the goal is not reached; their time is counted. **The error is the distance from the target to the TRUE forward \
         kinematics of the final joint angles.**\n\n",
        cfg.robot,
        t.point,
        schema.meta.chain,
        schema.summary(),
        b[0],
        b[1],
        b[2],
        b[3],
        b[4],
        b[5],
        b[1] - b[0],
        b[3] - b[2],
        b[5] - b[4],
        t.q0.iter()
            .map(|v| format!("{:.0}", v.to_degrees()))
            .collect::<Vec<_>>()
            .join(", "),
        cfg.steps,
        cfg.restarts,
        if t.learnt_in_box {
            "its point in the box it was learnt in"
        } else {
            "anywhere in the limits: it was learnt over the whole range"
        }
    );
    md.push_str(
        "| set | body | targets | RMSE (mm) | std (mm) | RMSE x / y / z (mm) | median | p99 | max | ≤ 1 mm | reached (model) | restarts | steps | µs/reach (1 thread, median) | reaches/s (all cores) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for s in &t.stats {
        md.push_str(&fmt_stats_row(s));
        md.push('\n');
    }
    md
}

/// Writes table3.{md,csv,json} (and for the iCub the figures) into `dir`.
pub fn write_table3(
    cfg: &ReachReportConfig,
    schema: &Schema,
    t: &Table3,
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    let icub = t.figures.is_some();
    let mut md = table3_head(cfg, schema, t, command);
    if icub {
        md.push_str(
            "\nPaper (Bhat et al. 2016, iCub simulator, 24,000 targets in the workspace): RMSE \
             3.073 mm, std 2.984 mm, per axis RMSE [4.12, 3.11, 1.30] mm. Peer numbers for \
             context: a compiled Levenberg–Marquardt IK solver on this chain gets 85 % \
             of whole-range targets within 1 mm from a single start (99.5 % with up to 100 \
             restarts) in 38 µs median.\n",
        );
    } else {
        md.push_str(
            "\nPaper (Bhat et al. 2016, Table 5a, TX90 simulated reaching): RMSE 0.0377 (cm in \
             the text: 0.377 mm).\n",
        );
    }
    let learnt_box = &t.stats[0];
    if let Some(m) = &t.timing {
        let (flops, rate) = (m.flops, m.rate_gflops);
        let achieved = flops * learnt_box.mean_steps / (learnt_box.median_us_1thread * 1e-6) / 1e9;
        md.push_str(&format!(
            "\n## Timing\n\n\
         One relaxation step through the learnt map costs {flops:.0} floating-point operations \
         (network forward pass and the {}-output backward pass for the Jacobian, 2 per \
         multiply–add, plus S = B A Bᵀ and Δq). The compiled network's Jacobian kernel runs at \
         {rate:.1} GFLOP/s on one thread here; a whole reach (workspace box, learnt) averages \
         {:.1} steps in {:.1} µs median, i.e. {achieved:.1} GFLOP/s including the eigen-solve and \
         bookkeeping. For scale, this machine's measured single-thread 2000×2000 matrix multiply \
         reaches 48–52 GFLOP/s (facts/rust-deps.md): the small matrices of one step (at most \
         {}) keep a reach latency-bound, far from that peak. The machine is shared and noisy \
         (the same run varies by up to 2× from one minute to the next): each set ran three times \
         on one thread and three times on every core, and the least disturbed run of each is \
         reported.\n",
            m.outputs, learnt_box.mean_steps, learnt_box.median_us_1thread, m.widest,
        ));
    }
    dir.write("table3.csv", &stats_csv(&t.stats))?;
    dir.write(
        "table3.json",
        &serde_json::to_string_pretty(&serde_json::json!({
            "command": command,
            "robot": cfg.robot,
            "box_mm": cfg.box_mm,
            "start_posture_rad": t.q0,
            "flops_per_step": t.timing.as_ref().map(|m| m.flops),
            "jacobian_gflops_1thread": t.timing.as_ref().map(|m| m.rate_gflops),
            "sets": t.stats,
        }))
        .map_err(|e| Error::Invalid(format!("json: {e}")))?,
    )?;
    if let Some(f) = &t.figures {
        md.push_str(&figures_icub(t, f, dir)?);
    }
    dir.write("table3.md", &md)?;
    Ok(())
}

/// Writes Figs. 5d, 5a–c and 7 for the iCub; returns their Markdown section.
fn figures_icub(t: &Table3, f: &IcubFigures, dir: &ReportDir) -> Result<String> {
    let mut md = String::from("\n## Figures\n\n");
    md.push_str(&fig5d(&f.fig5d, dir)?);
    md.push_str(&fig5abc(t, &f.fig5abc, dir)?);
    md.push_str(&fig7(t, &f.fig7, dir)?);
    Ok(md)
}

fn fig5d(f: &Fig5d, dir: &ReportDir) -> Result<String> {
    let mut csv = Csv::new(&[
        "x_mm",
        "y_mm",
        "z_mm",
        "distance_to_workspace_mm",
        "learnt_true_miss_mm",
        "exact_miss_mm",
    ]);
    let (mut pts_l, mut pts_e) = (Vec::new(), Vec::new());
    for (t, d_ws, miss_l, miss_e) in &f.rows {
        pts_l.push((*d_ws, *miss_l));
        pts_e.push((*d_ws, *miss_e));
        csv.row(&[
            format!("{:.2}", t[0]),
            format!("{:.2}", t[1]),
            format!("{:.2}", t[2]),
            format!("{d_ws:.3}"),
            format!("{miss_l:.3}"),
            format!("{miss_e:.3}"),
        ]);
    }
    dir.write("fig5d.csv", &csv.finish())?;
    let far = pts_e.iter().map(|p| p.0).fold(0.0, f64::max);
    plot::scatter(
        &dir.path("fig5d.svg"),
        "Fig. 5d: distance to the target against distance of the target to the workspace",
        "target's distance to the nearest reachable point (mm)",
        "final distance to the target (mm)",
        &[
            ("exact kinematics", pts_e.clone()),
            ("learnt schema (true body)", pts_l.clone()),
        ],
        &[("y = x", vec![(0.0, 0.0), (far, far)])],
    )?;
    let (g, lo, hi) = (f.grid, f.lo, f.hi);
    let (inside, outside, outside_ok) = (f.inside, f.outside, f.outside_ok);
    Ok(format!(
        "**Fig. 5d** (`fig5d.svg`, `fig5d.csv`): {} targets on a {}×{}×{} grid over x [{:.0}, \
         {:.0}], y [{:.0}, {:.0}], z [{:.0}, {:.0}] mm, in and outside the workspace. A \
         target's distance to the workspace is the smaller of its distance to the nearest of {} \
         true palm positions of random postures over the whole joint range and the best of 100 \
         imagined restarts of the exact body (below 1 mm counts as inside). Inside: {inside} \
         targets. Outside: {outside} targets; with the exact body and the default reach (up to \
         10 restarts), {outside_ok} of them end within 5 mm of that nearest reachable distance: \
         the arm extends toward the target and stops at the edge (graceful degradation, no \
         failure). The learnt schema was trained in the frontal box only, so far outside it the \
         schema itself is wrong; the plot shows both.\n\n",
        f.rows.len(),
        g[0],
        g[1],
        g[2],
        lo[0],
        hi[0],
        lo[1],
        hi[1],
        lo[2],
        hi[2],
        f.cloud
    ))
}

/// A motion as the 3D view's trajectory file, driven by the learnt schema.
fn record(
    net: &PmpNetwork,
    tr: &Trajectory,
    targets: &[(&str, [f64; 3])],
) -> crate::io::trajectory::TrajectoryFile {
    let targets: Vec<(String, [f64; 3])> =
        targets.iter().map(|(p, t)| (p.to_string(), *t)).collect();
    tr.to_file(net, None, Some("the learnt schema".into()), &targets)
}

fn fig5abc(t: &Table3, f: &Fig5abc, dir: &ReportDir) -> Result<String> {
    let (both, traj, right, left) = (&f.body, &f.trajectory, f.right, f.left);
    trajectory_plots(
        &dir.path("fig5abc.svg"),
        both,
        traj,
        &[0, 1],
        "Fig. 5a–c, bimanual",
    )?;
    dir.write("fig5abc.csv", &trajectory_csv(both, traj))?;
    crate::view::reach::view(
        &t.model,
        &record(both, traj, &[("r_palm", right), ("l_palm", left)]),
        "Fig. 5a-c: a bimanual mirror reach",
    )?
    .write_html(&dir.path("fig5abc.html"))?;
    let qf = traj.q_at(traj.len() - 1);
    let asym = f.asymmetry_deg;
    Ok(format!(
        "**Fig. 5a–c** (`fig5abc.svg` hand paths, `fig5abc-xyz.svg` x/y/z over time, \
         `fig5abc-joints.svg` the 17 joint angles, `fig5abc.csv`, `fig5abc.html` in 3D): both hands reach mirror \
         targets ({:.0}, ±{:.0}, {:.0}) mm at once, the torso shared (sum node) and the left arm \
         driven by the right arm's schema through the mirror rule. Verdict {:?}, residual \
         {:.4} mm (model); largest left/right joint difference {asym:.4}°; torso roll and yaw \
         end at {:.4}° and {:.4}°.\n\n",
        right[0],
        right[1],
        right[2],
        f.summary.verdict,
        f.summary.residual_mm,
        qf[1].to_degrees(),
        qf[2].to_degrees()
    ))
}

fn fig7(t: &Table3, f: &Fig7, dir: &ReportDir) -> Result<String> {
    let target = f.target;
    let (learnt_alone, s_alone, tr_alone) = &f.alone;
    let (with_torso, s_with, tr_with) = &f.with_torso;
    let path = |tr: &Trajectory, a: usize, b: usize| point_path(tr, 0, a, b);
    plot::lines(
        &dir.path("fig7_paths.svg"),
        "Fig. 7: arm alone (torso frozen) and arm + torso, palm path (x, z)",
        "x (mm)",
        "z (mm)",
        &[
            ("arm alone", path(tr_alone, 0, 2)),
            ("arm + torso", path(tr_with, 0, 2)),
            (
                "target",
                vec![(target[0], target[2]), (target[0] + 0.01, target[2])],
            ),
        ],
        false,
    )?;
    let torso: Vec<(String, Vec<(f64, f64)>)> = ["torso_pitch", "torso_roll", "torso_yaw"]
        .iter()
        .enumerate()
        .map(|(j, n)| (n.to_string(), joint_deg(tr_with, j)))
        .collect();
    plot::lines(
        &dir.path("fig7_torso.svg"),
        "Fig. 7: torso joints over time (arm + torso)",
        "t (s)",
        "deg",
        &plot::named(&torso),
        false,
    )?;
    let model = &t.model;
    let mut v7 = crate::view::View::new("Fig. 7: the torso recruited");
    let icub = v7.add_robot(model, nalgebra::Isometry3::identity(), &["r_palm"])?;
    for (net, tr, layer, label) in [
        (
            learnt_alone,
            tr_alone,
            "arm alone (torso frozen)",
            "arm alone: ",
        ),
        (with_torso, tr_with, "executed", "arm + torso: "),
    ] {
        let rec = record(net, tr, &[("r_palm", target)]);
        crate::view::reach::add_reach(&mut v7, icub, model, &rec, layer, label)?;
    }
    v7.write_html(&dir.path("fig7.html"))?;
    let (true_alone, true_with) = f.true_mm;
    Ok(format!(
        "**Fig. 7** (`fig7_paths.svg`, `fig7_torso.svg`, `fig7.html` in 3D): target ({:.1}, {:.1}, {:.1}) mm, the \
         one of 2,000 workspace targets the arm alone (exact body, torso frozen) misses by the \
         most while arm + torso reach it. Learnt schema, arm alone: {:?}, true distance \
         {true_alone:.1} mm. Arm + torso: {:?}, true distance {true_with:.2} mm.\n",
        target[0], target[1], target[2], s_alone.verdict, s_with.verdict
    ))
}

/// Point `p`'s path along `traj` on the axes `a` and `b` (mm).
fn point_path(traj: &Trajectory, p: usize, a: usize, b: usize) -> Vec<(f64, f64)> {
    (0..traj.len())
        .map(|i| {
            let v = traj.point_at(i, p);
            (v[a], v[b])
        })
        .collect()
}

/// Joint `j`'s angle along `traj` over time (s, deg).
fn joint_deg(traj: &Trajectory, j: usize) -> Vec<(f64, f64)> {
    (0..traj.len())
        .map(|i| (traj.t[i], traj.q_at(i)[j].to_degrees()))
        .collect()
}

/// A trajectory as CSV: time, joints (rad), every point (mm); the trajectory file's table
/// ([`crate::io::trajectory::TrajectoryFile::to_csv`]).
pub fn trajectory_csv(net: &PmpNetwork, traj: &Trajectory) -> String {
    traj.to_file(net, None, None, &[]).to_csv()
}

/// Three SVGs of a motion: the points' paths (x–y and x–z) at `path`, and `-xyz` (coordinates over
/// time) and `-joints` (joint angles over time) beside it.
pub fn trajectory_plots(
    path: &std::path::Path,
    net: &PmpNetwork,
    traj: &Trajectory,
    points: &[usize],
    title: &str,
) -> Result<()> {
    let mut series = Vec::new();
    for &p in points {
        for (a, b, tag) in [(0, 1, "x, y"), (0, 2, "x, z")] {
            series.push((
                format!("{} ({tag})", net.points[p]),
                point_path(traj, p, a, b),
            ));
        }
    }
    plot::lines(
        path,
        &format!("{title}: paths"),
        "x (mm)",
        "y or z (mm)",
        &plot::named(&series),
        false,
    )?;
    let with = |suffix: &str| {
        let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("plot");
        path.with_file_name(format!("{stem}-{suffix}.svg"))
    };
    let joints: Vec<(String, Vec<(f64, f64)>)> = net
        .joints
        .iter()
        .enumerate()
        .map(|(j, name)| (name.clone(), joint_deg(traj, j)))
        .collect();
    plot::lines(
        &with("joints"),
        &format!("{title}: joint angles"),
        "t (s)",
        "deg",
        &plot::named(&joints),
        false,
    )?;
    let mut xyz = Vec::new();
    for &p in points {
        for (k, ax) in ["x", "y", "z"].iter().enumerate() {
            xyz.push((
                format!("{} {ax}", net.points[p]),
                (0..traj.len())
                    .map(|i| (traj.t[i], traj.point_at(i, p)[k]))
                    .collect::<Vec<_>>(),
            ));
        }
    }
    plot::lines(
        &with("xyz"),
        &format!("{title}: position over time"),
        "t (s)",
        "mm",
        &plot::named(&xyz),
        false,
    )
}
