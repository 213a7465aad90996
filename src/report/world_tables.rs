//! The body in a physical world ([`crate::tasks::experiments::world`]): per world, the
//! schema's error learnt from the camera's sightings against the observations, the
//! description's beside it, reaches open and closed loop, the simulation's speed, changes
//! followed, and the assembly with contact, as Markdown and CSV.

use super::{Csv, ReportDir};
use crate::error::Result;
use crate::tasks::experiments::world::{AssemblyCellResult, WorldResult};
use crate::tasks::world_run::{Driver, Followed, WorldFigures};

/// The share (%) of misses `v` (mm) within `mm`.
pub fn within(v: &[f64], mm: f64) -> f64 {
    100.0 * v.iter().filter(|m| **m <= mm).count() as f64 / v.len().max(1) as f64
}

/// The median of `v` (NaN when empty).
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The worlds with their figures, in order.
fn with_figures(worlds: &[WorldResult]) -> impl Iterator<Item = (&WorldResult, &WorldFigures)> {
    worlds
        .iter()
        .filter_map(|w| w.figures.as_ref().map(|f| (w, f)))
}

/// Write `world.md`, `world_curve.csv`, `world_reaches.csv`, `world_recovery.csv` and
/// `world_speed.csv` into `dir`.
pub fn write_world(
    worlds: &[WorldResult],
    engine: &str,
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    let mut md = format!(
        "# The body in a physical world ({engine})\n\nCommand: `{command}`\n\n\
         Each world is a world file under examples/worlds/. The learner and the controller get \
         joint encoders and the markers the detector finds in the camera's frames; the world's \
         ground truth judges every figure: errors are RMSE over fresh looks against the true \
         marker positions as the robot's believed frame holds them.\n\n\
         ## Schema learnt from the camera vs observations\n\n\
         | world | observations | learnt RMSE (mm) | description (mm) |\n|---|---|---|---|\n"
    );
    let mut curve = Csv::new(&[
        "world",
        "observations",
        "learnt_rmse_mm",
        "description_rmse_mm",
    ]);
    for (e, f) in with_figures(worlds) {
        for p in &f.curve.points {
            md.push_str(&format!(
                "| {} | {} | {:.3} | {:.1} |\n",
                e.name, p.observations, p.rmse_mm, f.curve.nominal_rmse_mm
            ));
            curve.row(&[
                e.name.to_string(),
                p.observations.to_string(),
                format!("{:.4}", p.rmse_mm),
                format!("{:.4}", f.curve.nominal_rmse_mm),
            ]);
        }
    }
    md.push_str(
        "\n## Reaches, as the world measures them\n\n\
         Goals: where the description puts the hand for postures in the middle 80 % of each \
         joint's range. Open loop: the body model's motion played through the servos. Closed: \
         then up to 5 corrections of the virtual target by what is left, the hand as the camera \
         sees it (or, hidden, as the body model puts it at the encoders' reading).\n\n\
         | world | driver | goals | open: within 2 mm / median | closed: within 2 mm / median | hand seen at the end |\n\
         |---|---|---|---|---|---|\n",
    );
    let mut reaches = Csv::new(&[
        "world",
        "driver",
        "goal_x_m",
        "goal_y_m",
        "goal_z_m",
        "open_miss_mm",
        "closed_miss_mm",
        "corrections",
        "seen",
    ]);
    for (e, f) in with_figures(worlds) {
        for d in [Driver::Description, Driver::Learnt] {
            let rs: Vec<_> = f.run.reaches.iter().filter(|r| r.driver == d).collect();
            let open: Vec<f64> = rs.iter().map(|r| r.open_miss_m * 1e3).collect();
            let closed: Vec<f64> = rs.iter().map(|r| r.closed_miss_m * 1e3).collect();
            md.push_str(&format!(
                "| {} | {} ({} obs.) | {} | {:.1} % / {:.3} mm | {:.1} % / {:.3} mm | {:.0} % |\n",
                e.name,
                d.name(),
                if d == Driver::Learnt {
                    f.run.babbled.observed.data.len()
                } else {
                    0
                },
                rs.len(),
                within(&open, 2.0),
                median(open.clone()),
                within(&closed, 2.0),
                median(closed.clone()),
                100.0 * rs.iter().filter(|r| r.seen).count() as f64 / rs.len().max(1) as f64
            ));
            for r in rs {
                reaches.row(&[
                    e.name.to_string(),
                    d.name().to_string(),
                    format!("{:.6}", r.goal[0]),
                    format!("{:.6}", r.goal[1]),
                    format!("{:.6}", r.goal[2]),
                    format!("{:.4}", r.open_miss_m * 1e3),
                    format!("{:.4}", r.closed_miss_m * 1e3),
                    r.corrections.to_string(),
                    (r.seen as u8).to_string(),
                ]);
            }
        }
    }
    md.push_str(
        "\n## Speed\n\n| world | looks babbled (complete) | babbling: simulated s / wall s | camera frames / wall s |\n|---|---|---|---|\n",
    );
    for (e, f) in with_figures(worlds) {
        let c = &f.curve;
        md.push_str(&format!(
            "| {} | {} ({}) | {:.1} / {:.1} ({:.2}× real time) | {:.1} |\n",
            e.name,
            c.looks,
            c.looks - c.incomplete,
            c.sim_seconds,
            c.wall_seconds,
            c.sim_seconds / c.wall_seconds.max(1e-9),
            c.looks as f64 / c.wall_seconds.max(1e-9)
        ));
    }
    if !worlds.is_empty() {
        extra_sections(worlds, &mut md, dir)?;
    }
    md.push_str("\nWorld files: ");
    md.push_str(
        &with_figures(worlds)
            .map(|(e, _)| e)
            .map(|e| format!("`{}`", e.file))
            .collect::<Vec<_>>()
            .join(", "),
    );
    md.push('\n');
    dir.write("world.md", &md)?;
    dir.write("world_curve.csv", &curve.finish())?;
    dir.write("world_reaches.csv", &reaches.finish())?;
    Ok(())
}

/// Observations to under the threshold over a change's streams: the median (a stream that
/// never got there counts as the longest) and how many never did.
fn firsts(followed: &[&Followed]) -> (Option<usize>, usize) {
    let mut v: Vec<usize> = followed
        .iter()
        .map(|f| f.first_under.unwrap_or(usize::MAX))
        .collect();
    v.sort_unstable();
    let never = v.iter().filter(|x| **x == usize::MAX).count();
    let mid = v.get(v.len() / 2).copied().filter(|x| *x != usize::MAX);
    (mid, never)
}

/// Write `world_recovery.md` (change recovery and speed alone) with `world_recovery.csv` and
/// `world_speed.csv` into `dir`.
pub fn write_world_recovery(
    worlds: &[WorldResult],
    engine: &str,
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    let mut md = format!(
        "# Following a change and speed in a physical world ({engine})\n\nCommand: `{command}`\n\n\
         The new parts of `bodyschema report world` alone, at the full report's size.\n"
    );
    if !worlds.is_empty() {
        extra_sections(worlds, &mut md, dir)?;
    }
    dir.write("world_recovery.md", &md)?;
    Ok(())
}

/// The change recovery and speed sections, with world_recovery.csv and world_speed.csv.
fn extra_sections(worlds: &[WorldResult], md: &mut String, dir: &ReportDir) -> Result<()> {
    let recovery = recovery_section(worlds, md);
    schemas_before(worlds, md);
    let speed = speed_section(worlds, md);
    dir.write("world_recovery.csv", &recovery)?;
    dir.write("world_speed.csv", &speed)?;
    Ok(())
}

/// The table of changes followed; returns world_recovery.csv.
fn recovery_section(worlds: &[WorldResult], md: &mut String) -> String {
    let first = &worlds[0].extra.recovery;
    let (streams, under) = (first.changes.first().map_or(0, |c| c.streams.len()), 1.0);
    md.push_str(&format!(
        "\n## Following a change in the world\n\n\
         Each world learns its chain schema from its babbled looks; then a change is carried \
         into the running simulation (a tool welded on or a link bent: the model reloaded with \
         the joints' state kept; an encoder slipped: an offset in the sensed joint) and the robot \
         keeps babbling, every complete look fed to the online follower (`schema::adapt`) from \
         where it stood before the change. After each observation the followed schema is judged \
         against the true markers on fresh looks taken after the change. {streams} streams \
         (seeds) per change; observations to under {under} mm: the median (a stream that never \
         got there within its budget counts as the longest) and how many never did. \
         *Measured noise*: the follower takes each sighting with the covariance the \
         detector states for it (larger along the camera's ray and for far markers), scaled to \
         the residuals its fit left in the sightings (from the sightings alone; where a world \
         states no covariance, the noise per axis the fit left); *2 mm*: the kinematic \
         camera's noise along every axis, the follower's default. \"no change\" is the control: any change detected there is a \
         false alarm.\n\n\
         | world | change | error at the change | measured noise: obs. to < {under} mm, median / never | changes detected | worst at the end | 2 mm: obs. to < {under} mm, median / never | worst at the end | budget (obs.) |\n\
         |---|---|---|---|---|---|---|---|---|\n"
    ));
    let mut csv = Csv::new(&[
        "world",
        "change",
        "seed",
        "follower",
        "noise_mm",
        "observations",
        "error_at_change_mm",
        "error_after_5_mm",
        "error_after_10_mm",
        "error_after_25_mm",
        "error_after_50_mm",
        "error_at_end_mm",
        "first_under_1mm",
        "changes_detected",
        "kept",
    ]);
    let show = |m: Option<usize>, never: usize, n: usize| {
        format!(
            "{} / {never} of {n}",
            m.map_or("never".to_string(), |v| v.to_string())
        )
    };
    for e in worlds {
        let r = &e.extra.recovery;
        for c in &r.changes {
            let meas: Vec<&Followed> = c.streams.iter().map(|s| &s.measured).collect();
            let given: Vec<&Followed> = c.streams.iter().map(|s| &s.given).collect();
            let worst = |f: &[&Followed]| {
                f.iter()
                    .filter_map(|f| f.error_mm.last().copied())
                    .fold(0.0f64, f64::max)
            };
            let (mm, mn) = firsts(&meas);
            let (gm, gn) = firsts(&given);
            let at_change = meas
                .first()
                .and_then(|f| f.error_mm.first().copied())
                .unwrap_or(f64::NAN);
            let budget = meas
                .iter()
                .map(|f| f.error_mm.len().saturating_sub(1))
                .min()
                .unwrap_or(0);
            md.push_str(&format!(
                "| {} | {} | {:.2} mm | {} | {} | {:.3} mm | {} | {:.3} mm | {budget} |\n",
                e.name,
                c.change,
                at_change,
                show(mm, mn, meas.len()),
                meas.iter().map(|f| f.detected).sum::<usize>(),
                worst(&meas),
                show(gm, gn, given.len()),
                worst(&given),
            ));
            for s in &c.streams {
                for (label, noise, f) in [
                    ("measured", r.measured_noise_mm, &s.measured),
                    ("given", r.given_noise_mm, &s.given),
                ] {
                    let at = |i: usize| {
                        f.error_mm
                            .get(i)
                            .map_or(String::new(), |v| format!("{v:.4}"))
                    };
                    csv.row(&[
                        e.name.to_string(),
                        c.change.clone(),
                        s.seed.to_string(),
                        label.to_string(),
                        format!("{noise:.4}"),
                        f.error_mm.len().saturating_sub(1).to_string(),
                        at(0),
                        at(5),
                        at(10),
                        at(25),
                        at(50),
                        at(f.error_mm.len().saturating_sub(1)),
                        f.first_under.map_or(String::new(), |v| v.to_string()),
                        f.detected.to_string(),
                        f.kept.map_or(String::new(), |k| k.to_string()),
                    ]);
                }
            }
        }
    }
    csv.finish()
}

/// The schemas before the changes.
fn schemas_before(worlds: &[WorldResult], md: &mut String) {
    md.push_str("\nThe schemas before the changes:\n\n| world | learnt from (complete looks) | error before any change | noise the fit left (per axis) | the detector's stated covariances, scaled by |\n|---|---|---|---|---|\n");
    for e in worlds {
        let r = &e.extra.recovery;
        md.push_str(&format!(
            "| {} | {} | {:.3} mm | {:.3} mm | {} |\n",
            e.name,
            r.learnt_from,
            r.before_mm,
            r.measured_noise_mm,
            r.stated_scale
                .map_or_else(|| "none stated".to_string(), |k| format!("{k:.3}"))
        ));
    }
}

/// Where the wall time goes; returns world_speed.csv.
fn speed_section(worlds: &[WorldResult], md: &mut String) -> String {
    md.push_str(
        "\n## Where the wall time goes\n\n\
         Babbled looks, each settled then looked at: the settling's simulated and wall time, \
         and the look's (the frame rendered, read back with its depths, and the detector). Then \
         reaches of the description to the report's goals, followed with the camera taking a \
         frame every 0.1 s of simulated time (10 Hz) during the motion. The frame's cost with \
         MuJoCo's default 4× multisampling (what the world rendered with before) and without \
         (as it renders now: the detector thresholds each pixel, so blended edges only shrink \
         the blobs) is measured in the same run on the same state.\n\n\
         | world | settling per look: simulated s / wall ms | look: wall ms | frame 640×480, 4× multisampled / not: ms (ratio) | detector ms | reaching with the camera at 10 Hz: simulated s / wall s | × real time | frames / wall s |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    let mut speed = Csv::new(&[
        "world",
        "looks",
        "settle_sim_s_per_look",
        "settle_wall_ms_per_look",
        "look_wall_ms",
        "frame_ms_4x_multisampled",
        "frame_ms_not",
        "detector_ms",
        "reaches",
        "camera_hz",
        "follow_sim_s",
        "follow_wall_s",
        "follow_frames",
    ]);
    for e in worlds {
        let s = &e.extra.speed;
        let [multi, single, find] = e.extra.frame_ms.unwrap_or([f64::NAN; 3]);
        md.push_str(&format!(
            "| {} | {:.3} / {:.2} | {:.2} | {:.1} / {:.1} ({:.2}×) | {:.2} | {:.1} / {:.1} | {:.2}× | {:.1} |\n",
            e.name,
            s.settle_sim_s,
            s.settle_wall_ms,
            s.look_wall_ms,
            multi,
            single,
            multi / single,
            find,
            s.follow_sim_s,
            s.follow_wall_s,
            s.follow_sim_s / s.follow_wall_s.max(1e-9),
            s.follow_frames as f64 / s.follow_wall_s.max(1e-9)
        ));
        speed.row(&[
            e.name.to_string(),
            s.looks.to_string(),
            format!("{:.4}", s.settle_sim_s),
            format!("{:.3}", s.settle_wall_ms),
            format!("{:.3}", s.look_wall_ms),
            format!("{multi:.3}"),
            format!("{single:.3}"),
            format!("{find:.3}"),
            s.reaches.to_string(),
            format!("{}", s.camera_hz),
            format!("{:.3}", s.follow_sim_s),
            format!("{:.3}", s.follow_wall_s),
            s.follow_frames.to_string(),
        ]);
    }
    speed.finish()
}

/// The columns of one assembly trial in a CSV, after what identifies its run.
pub const ASSEMBLY_COLUMNS: [&str; 13] = [
    "trial",
    "success",
    "failed",
    "pushes",
    "pushed_mm",
    "above_floor_mm",
    "lateral_mm",
    "tilt_deg",
    "max_force_n",
    "robot_contacts",
    "corrections",
    "looks",
    "sim_s",
];

/// Trial `i`'s cells under [`ASSEMBLY_COLUMNS`].
pub fn assembly_cells(
    i: usize,
    t: &crate::tasks::assembly::physical::PhysicalOutcome,
) -> Vec<String> {
    vec![
        i.to_string(),
        t.success.to_string(),
        t.failed
            .map_or("none".into(), |s| format!("{s:?}").to_lowercase()),
        t.pushes.to_string(),
        format!("{:.1}", t.pushed_m * 1e3),
        format!("{:.3}", t.above_floor_mm),
        format!("{:.3}", t.lateral_mm),
        format!("{:.2}", t.tilt_deg),
        format!("{:.2}", t.max_force_n),
        t.robot_contacts.to_string(),
        t.corrections.to_string(),
        t.looks.to_string(),
        format!("{:.2}", t.seconds),
    ]
}

/// Write `world_assembly.md` and `world_assembly.csv` (one row per trial) into `dir`.
pub fn write_world_assembly(
    entries: &[AssemblyCellResult],
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    use crate::tasks::assembly::physical::PhysicalStage as S;
    let mut md = format!(
        "# The fuse-box assembly with contact, in MuJoCo and in the computed world\n\nRegenerate: `{command}`\n\n\
         Each trial draws a layout (the fuse and the box on the table). When imagination says the \
         inserting arm cannot bring the fuse over the seen hole, the other arm of a two-arm cell \
         pushes the box toward it by the smallest shift imagination accepts (its finger, a solid \
         ball that is also its marker, servoed against the box as the camera sees both). Then the \
         inserting arm picks the fuse by its knob, carries it over the box, aligns it over the hole \
         through the camera and lowers it in. One pipeline runs in both worlds. MuJoCo judges by \
         contact: the fuse seated (its bottom within 3 mm of the hole's floor, inside the hole, \
         within 15° of upright), the fuse and the box never pressing harder than 40 N, and no link \
         touching the table, the box (but the pushing finger, while it pushes) or the floor. The \
         computed world (servos that reach their command, a camera that errs on exact positions) \
         judges the same seat by geometry: a held fuse stops on the box's top or the hole's floor, \
         a released one falls straight down; it measures no force. The same layouts run with the \
         description and with the schema learnt from the camera in the arm's own world. The \
         iCub's left arm stands by (its cell needs no push in these layouts).\n\n\
         | cell | world | driven by | trials | success | paper | box pushed | push failed | pick failed | off its seat | too hard | collision | not seen | lateral (median) | force (median / max) | corrections (mean) | sim s / trial | wall s / trial |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    let mut csv = Csv::new(&[&["cell", "world", "driver"][..], &ASSEMBLY_COLUMNS[..]].concat());
    for e in entries {
        for r in &e.figures.runs {
            let o = &r.outcomes;
            let n = o.len().max(1) as f64;
            let count = |s: S| o.iter().filter(|t| t.failed == Some(s)).count();
            let ok = o.iter().filter(|t| t.success).count();
            let forces: Vec<f64> = o.iter().map(|t| t.max_force_n).collect();
            let max_force = forces.iter().copied().fold(0.0f64, f64::max);
            md.push_str(&format!(
                "| {} | {} | {} | {} | **{:.1} %** | {:.0} % | {} | {} | {} | {} | {} | {} | {} | {:.2} mm | {:.1} / {:.1} N | {:.1} | {:.1} | {:.2} |\n",
                e.name,
                e.world,
                r.driver,
                o.len(),
                100.0 * ok as f64 / n,
                e.paper_pct,
                o.iter().filter(|t| t.pushes > 0).count(),
                count(S::Push),
                count(S::Pick),
                count(S::Insert),
                count(S::Force),
                count(S::Collision),
                count(S::See),
                median(o.iter().filter(|t| t.failed != Some(S::See)).map(|t| t.lateral_mm).collect()),
                median(forces),
                max_force,
                o.iter().map(|t| t.corrections as f64).sum::<f64>() / n,
                o.iter().map(|t| t.seconds).sum::<f64>() / n,
                r.wall_seconds / n,
            ));
            for (i, t) in o.iter().enumerate() {
                let mut row = vec![
                    e.name.replace(',', ";"),
                    e.world.to_string(),
                    r.driver.to_string(),
                ];
                row.extend(assembly_cells(i, t));
                csv.row(&row);
            }
        }
    }
    md.push_str("\nThe schemas were learnt from the camera alone:\n\n");
    for e in entries {
        md.push_str(&format!(
            "- {} in {} (`{}`): {} complete looks, {:.0} s of wall time to babble and fit.\n",
            e.name, e.world, e.files, e.figures.looks, e.figures.learn_seconds
        ));
    }
    md.push_str(
        "\nThe paper's figures are its real cells' (SPEC §6): the iCub 60 % over 40 trials, two \
         Staubli arms 95 %.\n",
    );
    dir.write("world_assembly.md", &md)?;
    dir.write("world_assembly.csv", &csv.finish())?;
    Ok(())
}
