//! Acting reports on the iCub's right arm + torso through the shipped schema, judged
//! on the exact body: the alignment loop (Fig. 8) with its Monte-Carlo success rates at several
//! perception noise levels, and bump paths over obstacles (Fig. 10) over random layouts.

use std::sync::Arc;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::{Csv, ReportDir, plot};
use crate::babble::{BabbleParams, babble};
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model, builtin};
use crate::pmp::preset::{Knowledge, Twin};
use crate::pmp::*;
use crate::report::reach_tables::ReachReportConfig;
use crate::schema::Schema;
use crate::tasks::align::{AlignParams, AlignRig};
use crate::tasks::avoid::{self, AvoidParams};
use crate::tasks::geometry::{P3, Shape};
use crate::tasks::perception::{Eye, PerceptionParams};

/// Sizes of the acting reports.
#[derive(Debug, Clone)]
pub struct ActReportConfig {
    /// Monte-Carlo trials per row of the alignment table.
    pub trials: usize,
    /// Layouts with a path the obstacle report runs (more are drawn until that many have one).
    pub layouts: usize,
    /// Seed of the random draws (start postures, holes, layouts, perception).
    pub seed: u64,
    /// Height of the table top in the iCub root frame (mm).
    pub table_z_mm: f64,
}

impl ActReportConfig {
    /// The full-size reports on the iCub: 1,000 trials, 1,000 layouts, the table at −60 mm.
    pub fn icub() -> ActReportConfig {
        ActReportConfig {
            trials: 1000,
            layouts: 1000,
            seed: 21,
            table_z_mm: -60.0,
        }
    }
    /// The same with 100 trials and 100 layouts: a fast run.
    pub fn quick(mut self) -> Self {
        self.trials = 100;
        self.layouts = 100;
        self
    }
}

struct Rig {
    twin: Twin,
    hand: Chain,
    /// In-box postures (exact chain order = body order), their palms (mm).
    starts: Vec<(Vec<f64>, P3)>,
}

fn rig(model: &Arc<Model>, schema: &Schema, n: usize, seed: u64) -> Result<Rig> {
    // The assembly cell's right arm + torso and its exact hand chain (checked to share joints).
    let cell =
        crate::tasks::assembly::Cell::icub(model, &Knowledge::Schema(Box::new(schema.clone())))?;
    let (twin, hand) = (cell.right, cell.right_hand);
    let data = babble(
        &hand,
        &BabbleParams {
            samples: n,
            seed,
            noise_mm: 0.0,
            workspace: Some(ReachReportConfig::icub().aabb()?),
            max_draws_per_sample: 100_000,
            ranges: None,
        },
    )?;
    let starts = (0..data.len())
        .map(|i| {
            let x = data.positions_of(i);
            (
                data.joints_of(i).to_vec(),
                [x[0] * 1e3, x[1] * 1e3, x[2] * 1e3],
            )
        })
        .collect();
    Ok(Rig { twin, hand, starts })
}

/// One Monte-Carlo row of the alignment loop.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AlignRow {
    /// Size of the shared perception bias at the scene's centre (mm).
    pub bias_mm: f64,
    /// Change of the bias across the scene (mm of bias per mm of distance).
    pub gradient: f64,
    /// Standard deviation of the independent perception noise per axis (mm).
    pub noise_mm: f64,
    /// The loop pooled its looks (true) or judged each single look (false).
    pub pooled: bool,
    /// Trials run at this setting.
    pub trials: usize,
    /// Layouts imagination turned down (hole out of reach) before these trials.
    pub rejected: usize,
    /// Share of trials whose true final error is within the loop's tolerance (5 mm), 0–1.
    pub success: f64,
    /// Share of trials whose loop stopped on its criterion, not on its loop limit, 0–1.
    pub converged: f64,
    /// Loops per trial, averaged over the trials.
    pub mean_loops: f64,
    /// Most loops any trial ran.
    pub max_loops: usize,
    /// True final distance of the fuse from its place, averaged over the trials (mm).
    pub mean_error_mm: f64,
    /// 95th percentile of the true final error over the trials (mm).
    pub p95_error_mm: f64,
    /// Largest true final error over the trials (mm).
    pub max_error_mm: f64,
}

/// A hole on a 25 mm fuse box on the table, in the right arm's part of the workspace, drawn
/// until imagination (the schema, from the start posture) says the hand can bring the fuse
/// over it. Returns the hole and the number of layouts imagination turned down.
fn hole_for(
    rig: &Rig,
    q0: &[f64],
    grasp_down_mm: f64,
    r: &mut ChaCha8Rng,
    table_z: f64,
) -> Result<(P3, usize)> {
    let mut relax = Relaxation::new(&rig.twin.body);
    let mut rejected = 0;
    loop {
        let hole = [
            r.random_range(-400.0..-220.0),
            r.random_range(0.0..130.0),
            table_z + 25.0,
        ];
        let palm = [hole[0], hole[1], hole[2] + 30.0 + grasp_down_mm];
        let fields = Fields {
            attractors: vec![Attractor::new(
                &rig.twin.body,
                "r_palm",
                palm,
                Stiffness::Isotropic(1.0),
            )?],
            joint: JointField::default(),
        };
        let s = relax.relax(&fields, q0, &RelaxParams::default(), None)?;
        if s.verdict == Verdict::Reached {
            return Ok((hole, rejected));
        }
        rejected += 1;
        if rejected > 1000 {
            return Err(Error::Invalid("no reachable hole in 1,000 draws".into()));
        }
    }
}

fn align_row(
    rig: &Rig,
    cfg: &ActReportConfig,
    perception: PerceptionParams,
    pooled: bool,
) -> Result<AlignRow> {
    let params = AlignParams {
        pool: pooled,
        ..Default::default()
    };
    let outcomes: Vec<_> = (0..cfg.trials)
        .into_par_iter()
        .map(|i| {
            let mut r = ChaCha8Rng::seed_from_u64(cfg.seed * 1000 + i as u64);
            let (q0, _) = &rig.starts[i % rig.starts.len()];
            let grasp = AlignRig::grasp_below(&rig.hand, &rig.twin.body, q0, 40.0)?;
            let a = AlignRig {
                body: &rig.twin.body,
                hand: &rig.hand,
                grasp_mm: grasp,
                upright: None,
            };
            let (hole, rejected) = hole_for(rig, q0, 40.0, &mut r, cfg.table_z_mm)?;
            let mut eye = Eye::new(&perception, [-300.0, 60.0, 0.0], r.random())?;
            Ok((
                a.align(q0, hole, &mut eye, perception.noise_mm, &params)?,
                rejected,
            ))
        })
        .collect::<Result<Vec<_>>>()?;
    let rejected = outcomes.iter().map(|o| o.1).sum();
    let outcomes: Vec<_> = outcomes.into_iter().map(|o| o.0).collect();
    let n = outcomes.len() as f64;
    let mut errs: Vec<f64> = outcomes.iter().map(|o| o.true_error_mm).collect();
    errs.sort_by(f64::total_cmp);
    Ok(AlignRow {
        bias_mm: perception.bias_mm,
        gradient: perception.bias_gradient,
        noise_mm: perception.noise_mm,
        pooled,
        trials: outcomes.len(),
        rejected,
        success: outcomes
            .iter()
            .filter(|o| o.true_error_mm <= params.tolerance_mm)
            .count() as f64
            / n,
        converged: outcomes.iter().filter(|o| o.converged).count() as f64 / n,
        mean_loops: outcomes.iter().map(|o| o.loops.len() as f64).sum::<f64>() / n,
        max_loops: outcomes.iter().map(|o| o.loops.len()).max().unwrap_or(0),
        mean_error_mm: errs.iter().sum::<f64>() / n,
        p95_error_mm: errs[((errs.len() - 1) as f64 * 0.95) as usize],
        max_error_mm: *errs.last().unwrap_or(&f64::NAN),
    })
}

/// The alignment report: Fig. 8 (one trial) and the success table.
pub fn align_report(
    cfg: &ActReportConfig,
    schema: &Schema,
    dir: &ReportDir,
    command: &str,
    log: &mut dyn FnMut(&str),
) -> Result<Vec<AlignRow>> {
    let model = builtin::load("icub")?;
    let rig = rig(&model, schema, 500, cfg.seed)?;
    let levels = [
        (0.0, 0.0, 0.0),
        (15.0, 0.01, 0.0),
        (15.0, 0.01, 1.0),
        (15.0, 0.01, 2.0),
        (30.0, 0.02, 2.0),
        (15.0, 0.01, 4.0),
    ];
    let mut rows = Vec::new();
    for (b, g, n) in levels {
        for pooled in [true, false] {
            let p = PerceptionParams {
                bias_mm: b,
                bias_gradient: g,
                noise_mm: n,
            };
            let row = align_row(&rig, cfg, p, pooled)?;
            log(&format!(
                "align: bias {b} mm, gradient {g}, noise {n} mm, {}: {:.1} % within 5 mm, {:.2} \
                 loops",
                if pooled { "pooled" } else { "single looks" },
                100.0 * row.success,
                row.mean_loops
            ));
            rows.push(row);
        }
    }
    // Fig. 8: one trial at the test setting.
    let perception = PerceptionParams::default();
    let mut r = ChaCha8Rng::seed_from_u64(cfg.seed);
    let (q0, _) = &rig.starts[0];
    let a = AlignRig {
        body: &rig.twin.body,
        hand: &rig.hand,
        grasp_mm: AlignRig::grasp_below(&rig.hand, &rig.twin.body, q0, 40.0)?,
        upright: None,
    };
    let (hole, _) = hole_for(&rig, q0, 40.0, &mut r, cfg.table_z_mm)?;
    let mut eye = Eye::new(&perception, [-300.0, 60.0, 0.0], 7)?;
    let one = a.align(
        q0,
        hole,
        &mut eye,
        perception.noise_mm,
        &AlignParams::default(),
    )?;
    let k = |f: &dyn Fn(&crate::tasks::align::LoopRecord) -> f64| -> Vec<(f64, f64)> {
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
    let want = [hole[0], hole[1], hole[2] + 30.0];
    plot::scatter(
        &dir.path("fig8-fuse-path.svg"),
        "Fig. 8: the fuse seen and true, loop by loop (top view)",
        "x (mm)",
        "y (mm)",
        &[
            (
                "seen fuse",
                one.loops
                    .iter()
                    .map(|l| (l.seen_fuse[0], l.seen_fuse[1]))
                    .collect(),
            ),
            (
                "seen hole",
                one.loops
                    .iter()
                    .map(|l| (l.seen_hole[0], l.seen_hole[1]))
                    .collect(),
            ),
            ("true hole", vec![(want[0], want[1])]),
        ],
        &[(
            "true fuse",
            one.loops
                .iter()
                .map(|l| (l.true_fuse[0], l.true_fuse[1]))
                .collect(),
        )],
    )?;
    // The same trial in 3D: the arm loop by loop (1 s per move), the fuse true and seen, the
    // hole and where the fuse should end.
    {
        let m3 = |p: &P3| [p[0] * 1e-3, p[1] * 1e-3, p[2] * 1e-3];
        let mut v8 = crate::view::View::new("Fig. 8: the alignment loop (15 mm bias, 2 mm noise)");
        let icub = v8.add_robot(&model, nalgebra::Isometry3::identity(), &["r_palm"])?;
        let joints = crate::view::reach::joint_indices(&model, &rig.twin.body.joints)?;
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
        v8.write_html(&dir.path("fig8.html"))?;
    }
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
    for r in &rows {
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
    dir.write("alignment.csv", &csv.finish())?;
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
    for r in &rows {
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
    Ok(rows)
}

/// The obstacle report's figures.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AvoidSummary {
    /// Layouts drawn (to get the requested number with a path).
    pub layouts: usize,
    /// Paths re-planned with a wider margin after imagination predicted a near miss.
    pub replanned: usize,
    /// Smallest clearance of the imagined (schema) palm path.
    pub min_model_clearance_mm: f64,
    /// Layouts with a path imagination accepts: the ones run.
    pub with_path: usize,
    /// Of those, the paths that go straight (no bump).
    pub straight: usize,
    /// Paths whose true palm entered an obstacle (true clearance < 0).
    pub collisions: usize,
    /// Smallest clearance of the true palm path beyond the hand's radius, over the paths (mm).
    pub min_true_clearance_mm: f64,
    /// Smallest predicted clearance of the planned virtual path beyond the hand's radius, over
    /// the paths (mm).
    pub min_planned_clearance_mm: f64,
    /// Bump height averaged over the bumped paths (mm).
    pub mean_bump_mm: f64,
    /// Largest distance of the true palm from the moving virtual target, over the paths (mm).
    pub max_tracking_error_mm: f64,
    /// True palm's final distance from the goal, averaged over the paths (mm).
    pub mean_final_error_mm: f64,
}

/// Pull of the imagined goal posture during tracking (fraction per unit of progress).
const REST_GAIN: f64 = 0.01;

fn random_obstacle(r: &mut ChaCha8Rng, at: P3, table_z: f64) -> Shape {
    let h = r.random_range(20.0..50.0);
    match r.random_range(0..3) {
        0 => Shape::Box {
            center_mm: [at[0], at[1], table_z + 0.5 * h],
            size_mm: [r.random_range(20.0..60.0), r.random_range(20.0..60.0), h],
        },
        1 => {
            let rad = r.random_range(10.0..25.0);
            Shape::Sphere {
                center_mm: [at[0], at[1], table_z + rad],
                radius_mm: rad,
            }
        }
        _ => Shape::Cylinder {
            base_mm: [at[0], at[1], table_z],
            radius_mm: r.random_range(10.0..25.0),
            height_mm: h,
        },
    }
}

/// Bump paths over obstacles (Fig. 10) and the Monte-Carlo count of collisions.
pub fn avoid_report(
    cfg: &ActReportConfig,
    schema: &Schema,
    dir: &ReportDir,
    command: &str,
    log: &mut dyn FnMut(&str),
) -> Result<AvoidSummary> {
    let model = builtin::load("icub")?;
    let rig = rig(&model, schema, 4000, cfg.seed + 1)?;
    let params = AvoidParams::default();
    let replan = avoid::Replan::default();
    let table = cfg.table_z_mm;
    let low: Vec<(Vec<f64>, P3)> = rig
        .starts
        .iter()
        .filter(|(_, x)| x[2] >= table + 30.0 && x[2] <= table + 60.0)
        .cloned()
        .collect();
    if low.len() < 10 {
        return Err(Error::Invalid(
            "too few in-box postures with the palm 30–60 mm above the table".into(),
        ));
    }
    let relax = RelaxParams {
        steps: 100,
        ..Default::default()
    };
    // Start and goal points in the hand's workspace, 30–60 mm above the table.
    let restarts = rig.twin.body.random_postures(10, cfg.seed);
    type Layout = (
        P3,
        P3,
        Vec<Shape>,
        avoid::PlannedPath,
        avoid::Executed,
        usize,
    );
    let one = |i: usize| -> Result<Option<Layout>> {
        let mut r = ChaCha8Rng::seed_from_u64(cfg.seed * 7919 + i as u64);
        // Reachable by construction: palms of in-box postures near the table.
        let pick = |r: &mut ChaCha8Rng| low[r.random_range(0..low.len())].1;
        let (start, goal) = loop {
            let (s, g) = (pick(&mut r), pick(&mut r));
            if crate::tasks::geometry::dist(s, g) > 180.0 {
                break (s, g);
            }
        };
        let n_obs = r.random_range(1..=2);
        let obstacles: Vec<Shape> = (0..n_obs)
            .map(|_| {
                let s = r.random_range(0.4..0.6);
                let mut at = crate::tasks::geometry::lerp(start, goal, s);
                at[0] += r.random_range(-15.0..15.0);
                at[1] += r.random_range(-15.0..15.0);
                random_obstacle(&mut r, at, table)
            })
            .collect();
        // Bring the hand to the start, then track the path.
        let (q_in, _) = &rig.starts[i % rig.starts.len()];
        let to_start = Fields {
            attractors: vec![Attractor::new(
                &rig.twin.body,
                "r_palm",
                start,
                Stiffness::Isotropic(1.0),
            )?],
            joint: JointField::default(),
        };
        let mut rl = Relaxation::new(&rig.twin.body);
        rl.relax(&to_start, q_in, &RelaxParams::default(), None)?;
        let q0 = rl.posture().to_vec();
        // Imagine the reach first (with restarts): its final posture guides the tracking's
        // redundancy; a goal imagination cannot reach has no path.
        let direct = Fields {
            attractors: vec![Attractor::new(
                &rig.twin.body,
                "r_palm",
                goal,
                Stiffness::Isotropic(1.0),
            )?],
            joint: JointField::default(),
        };
        let mut best = Vec::new();
        let (sum, _, _) =
            rl.relax_with_restarts(&direct, &q0, &RelaxParams::default(), &restarts, &mut best)?;
        if sum.verdict != Verdict::Reached {
            return Ok(None);
        }
        let joint = JointField {
            rest: Some(RestPosture {
                posture: rl.posture().to_vec(),
                gain: REST_GAIN,
            }),
            ..Default::default()
        };
        // Plan, imagine the motion on the schema, and re-plan with a wider margin while the
        // imagined palm comes closer than the schema's error allowance.
        Ok(avoid::plan_imagined(
            &rig.twin.body,
            &rig.twin.truth,
            "r_palm",
            &q0,
            start,
            goal,
            &obstacles,
            &params,
            &replan,
            &joint,
            &relax,
        )?
        .map(|p| (start, goal, obstacles, p.plan, p.executed, p.replans)))
    };
    // Draw layouts until `cfg.layouts` of them have a path imagination accepts.
    let mut layouts: Vec<Option<Layout>> = Vec::new();
    while layouts.iter().flatten().count() < cfg.layouts {
        let from = layouts.len();
        let chunk: Vec<_> = (from..from + 256)
            .into_par_iter()
            .map(one)
            .collect::<Result<_>>()?;
        layouts.extend(chunk);
    }
    let mut kept = 0;
    layouts.retain(|l| {
        let keep = kept < cfg.layouts;
        kept += l.is_some() as usize;
        keep
    });
    let done: Vec<&Layout> = layouts.iter().flatten().collect();
    let bumps: Vec<f64> = done
        .iter()
        .map(|d| d.3.path.legs[0].bump_mm)
        .filter(|h| *h > 0.0)
        .collect();
    let s = AvoidSummary {
        layouts: layouts.len(),
        replanned: done.iter().filter(|d| d.5 > 0).count(),
        min_model_clearance_mm: done
            .iter()
            .map(|d| d.4.model_clearance_mm)
            .fold(f64::INFINITY, f64::min),
        with_path: done.len(),
        straight: done.len() - bumps.len(),
        collisions: done.iter().filter(|d| d.4.true_clearance_mm < 0.0).count(),
        min_true_clearance_mm: done
            .iter()
            .map(|d| d.4.true_clearance_mm)
            .fold(f64::INFINITY, f64::min),
        min_planned_clearance_mm: done
            .iter()
            .map(|d| d.3.clearance_mm)
            .fold(f64::INFINITY, f64::min),
        mean_bump_mm: bumps.iter().sum::<f64>() / bumps.len().max(1) as f64,
        max_tracking_error_mm: done
            .iter()
            .map(|d| d.4.tracking_error_mm)
            .fold(0.0, f64::max),
        mean_final_error_mm: done.iter().map(|d| d.4.final_error_mm).sum::<f64>()
            / done.len().max(1) as f64,
    };
    log(&format!(
        "obstacles: {} of {} layouts have a bump path; {} collisions; min true clearance {:.2} mm",
        s.with_path, s.layouts, s.collisions, s.min_true_clearance_mm
    ));
    // Fig. 10: the first bumped layout, side view along the path.
    if let Some((start, goal, obstacles, plan, ex, _)) = done
        .iter()
        .find(|d| d.3.path.legs[0].bump_mm > 0.0)
        .copied()
    {
        let len = crate::tasks::geometry::dist(*start, *goal);
        let along = |p: &P3| {
            (0..3)
                .map(|k| (p[k] - start[k]) * (goal[k] - start[k]))
                .sum::<f64>()
                / len
        };
        let planned: Vec<(f64, f64)> = (0..=100)
            .map(|i| {
                let p = plan.path.point(*start, *goal, i as f64 / 100.0);
                (along(&p), p[2])
            })
            .collect();
        let truth: Vec<(f64, f64)> = ex.true_path.iter().map(|p| (along(p), p[2])).collect();
        // Obstacle outlines: the points of a vertical slice through the path within the shape.
        let mut outline = Vec::new();
        for i in 0..=200 {
            let s = -0.1 + 1.2 * i as f64 / 200.0;
            let base = crate::tasks::geometry::lerp(*start, *goal, s);
            for j in 0..=80 {
                let z = table + j as f64;
                let p = [base[0], base[1], z];
                if obstacles.iter().any(|o| o.distance(p) <= 0.0) {
                    outline.push((along(&p), z));
                }
            }
        }
        // The same in 3D: the arm moving, the planned virtual target and the obstacles.
        let record = ex.trajectory.to_file(
            &rig.twin.body,
            None,
            Some("the learnt schema".into()),
            &[("r_palm".to_string(), *goal)],
        );
        let mut v10 = crate::view::reach::view(
            &model,
            &record,
            &format!(
                "Fig. 10: a bump path ({:.0} mm) over the obstacles",
                plan.path.legs[0].bump_mm
            ),
        )?;
        // Where the virtual target was at each sample: the time base as `avoid::execute` reads it.
        let t: Vec<f64> = ex.trajectory.t.clone();
        let duration = relax.time_base.duration();
        let planned_m: Vec<[f64; 3]> = t
            .iter()
            .map(|ti| {
                let xi = if duration.is_finite() && duration > 0.0 {
                    relax.time_base.xi(ti.min(duration))
                } else {
                    1.0
                };
                let p = plan.path.point(*start, *goal, xi);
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
            &format!(
                "Fig. 10: bump path ({:.0} mm) over the obstacles, side view",
                plan.path.legs[0].bump_mm
            ),
            "along the way (mm)",
            "z (mm)",
            &[("obstacle (slice)", outline)],
            &[("planned virtual target", planned), ("true palm", truth)],
        )?;
    }
    let mut csv = Csv::new(&[
        "layout",
        "bump_mm",
        "planned_clearance_mm",
        "true_clearance_mm",
        "tracking_error_mm",
        "final_error_mm",
    ]);
    for (i, d) in layouts.iter().enumerate() {
        if let Some(d) = d {
            csv.row(&[
                i.to_string(),
                format!("{:.2}", d.3.path.legs[0].bump_mm),
                format!("{:.3}", d.3.clearance_mm),
                format!("{:.3}", d.4.true_clearance_mm),
                format!("{:.3}", d.4.tracking_error_mm),
                format!("{:.3}", d.4.final_error_mm),
            ]);
        }
    }
    dir.write("obstacles.csv", &csv.finish())?;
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
        relax.steps,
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
    Ok(s)
}

/// Success rates of the assembly over random layouts of a scene.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AssemblySummary {
    /// Name of the scene.
    pub scene: String,
    /// Trials run.
    pub trials: usize,
    /// Share of trials whose pick succeeded, 0–1.
    pub pick: f64,
    /// Share of trials whose insertion succeeded, 0–1.
    pub insertion: f64,
    /// Share of trials whose pick and insertion both succeeded, 0–1.
    pub overall: f64,
    /// Share of trials in which the box was pushed, 0–1.
    pub pushed: f64,
    /// Alignment loops per trial, averaged over the trials.
    pub mean_align_loops: f64,
    /// True hand point's distance from the grasp point at the grasp, averaged over the trials
    /// that got to the grasp (mm).
    pub mean_grasp_error_mm: f64,
    /// True fuse axis's horizontal distance from the hole's centre at the end, averaged over
    /// the trials that got to the insertion (mm).
    pub mean_insertion_error_mm: f64,
    /// Imagination's plan (one look, no motion) predicted success.
    pub predicted: f64,
    /// Imagination's prediction agreed with the executed outcome.
    pub agreement: f64,
    /// Failure reasons and their counts.
    pub failures: Vec<(crate::tasks::assembly::Stage, usize)>,
    /// Two-arm cells: the arms' figures.
    pub arms: Option<ArmsSummary>,
    /// The iCub: pushes the left arm made with the torso recruited (the arm alone could not).
    pub torso_recruited: f64,
}

/// What the two arms of an industrial cell did to each other over the trials.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ArmsSummary {
    /// The cell's safety margin between the two arms' anticipated links (mm).
    pub safety_mm: f64,
    /// Schedules kept for pick and push, and their counts.
    pub schedules: Vec<(String, usize)>,
    /// Trials where the executed motions (true bodies, kept schedule) collided.
    pub collisions: usize,
    /// Smallest executed clearance over all trials (mm).
    pub min_executed_mm: f64,
    /// Smallest imagined clearance under the kept schedule over all trials (mm).
    pub min_predicted_mm: f64,
    /// Trials where pick and push would have collided had they run together (true bodies).
    pub together_collisions: usize,
    /// Of those, how many imagination did not predict (it would have run them together).
    pub missed: usize,
}

const ASSEMBLY_CSV_HEADER: &str = "trial,fuse_x_mm,fuse_y_mm,box_x_mm,box_y_mm,pick,pushed,push_mm,\
insertion,grasp_error_mm,insertion_error_mm,align_loops,schedule,arms_predicted_mm,\
arms_executed_mm,failure\n";

fn assembly_csv_row(t: &crate::tasks::assembly::Trial) -> String {
    let (sc, o) = (&t.scene, &t.outcome);
    let a = o.arms.as_ref();
    let opt = |f: &dyn Fn(&crate::tasks::assembly::pair::ArmsOutcome) -> String| {
        a.map(f).unwrap_or_default()
    };
    [
        t.index.to_string(),
        format!("{:.1}", sc.fuse.position_mm[0]),
        format!("{:.1}", sc.fuse.position_mm[1]),
        format!("{:.1}", sc.fuse_box.position_mm[0]),
        format!("{:.1}", sc.fuse_box.position_mm[1]),
        o.pick.to_string(),
        o.pushed.to_string(),
        format!("{:.1}", o.push_mm),
        o.insertion.to_string(),
        format!("{:.2}", o.grasp_error_mm),
        format!("{:.2}", o.insertion_error_mm),
        o.align_loops.to_string(),
        opt(&|a| a.schedule.label().to_string()),
        opt(&|a| format!("{:.1}", a.predicted_mm)),
        opt(&|a| format!("{:.1}", a.executed_mm)),
        o.failure
            .as_ref()
            .map_or(String::new(), |f| f.to_string().replace(',', ";")),
    ]
    .join(",")
        + "\n"
}

/// Counts and sums over the trials as they stream past, for [`AssemblySummary`].
#[derive(Default)]
struct AssemblyTally {
    n: usize,
    pick: usize,
    insertion: usize,
    overall: usize,
    pushed: usize,
    torso: usize,
    predicted: usize,
    agree: usize,
    /// (sum, count) over finite values.
    align_loops: (f64, usize),
    grasp_mm: (f64, usize),
    insertion_mm: (f64, usize),
    failures: std::collections::BTreeMap<crate::tasks::assembly::Stage, usize>,
    arms: Option<ArmsSummary>,
    schedules: std::collections::BTreeMap<String, usize>,
}

impl AssemblyTally {
    fn add(&mut self, t: &crate::tasks::assembly::Trial) {
        let (o, p) = (&t.outcome, &t.plan);
        let count = |c: &mut usize, yes: bool| *c += yes as usize;
        let mean = |m: &mut (f64, usize), v: f64| {
            if v.is_finite() {
                m.0 += v;
                m.1 += 1;
            }
        };
        self.n += 1;
        count(&mut self.pick, o.pick);
        count(&mut self.insertion, o.insertion);
        count(&mut self.overall, o.pick && o.insertion);
        count(&mut self.pushed, o.pushed);
        count(&mut self.torso, o.torso_recruited);
        count(&mut self.predicted, p.feasible);
        count(&mut self.agree, p.feasible == (o.pick && o.insertion));
        mean(&mut self.align_loops, o.align_loops as f64);
        mean(&mut self.grasp_mm, o.grasp_error_mm);
        mean(&mut self.insertion_mm, o.insertion_error_mm);
        if let Some(f) = &o.failure {
            *self.failures.entry(f.stage).or_default() += 1;
        }
        if let Some(a) = &o.arms {
            use crate::tasks::assembly::pair::Schedule;
            let together = a.schedule != Schedule::InserterAlone && a.executed_together_mm < 0.0;
            *self
                .schedules
                .entry(a.schedule.label().to_string())
                .or_default() += 1;
            let s = self.arms.get_or_insert(ArmsSummary {
                safety_mm: a.safety_mm,
                schedules: Vec::new(),
                collisions: 0,
                min_executed_mm: f64::INFINITY,
                min_predicted_mm: f64::INFINITY,
                together_collisions: 0,
                missed: 0,
            });
            count(&mut s.collisions, a.collided());
            s.min_executed_mm = s.min_executed_mm.min(a.executed_mm);
            s.min_predicted_mm = s.min_predicted_mm.min(a.predicted_mm);
            count(&mut s.together_collisions, together);
            count(&mut s.missed, together && a.schedule == Schedule::Together);
        }
    }

    fn summary(self, scene: &str, trials: usize) -> AssemblySummary {
        let n = trials.max(1) as f64;
        let rate = |c: usize| c as f64 / n;
        let mean = |m: (f64, usize)| m.0 / m.1.max(1) as f64;
        AssemblySummary {
            scene: scene.to_string(),
            trials,
            pick: rate(self.pick),
            insertion: rate(self.insertion),
            overall: rate(self.overall),
            pushed: rate(self.pushed),
            mean_align_loops: mean(self.align_loops),
            mean_grasp_error_mm: mean(self.grasp_mm),
            mean_insertion_error_mm: mean(self.insertion_mm),
            predicted: rate(self.predicted),
            agreement: rate(self.agree),
            failures: self.failures.into_iter().collect(),
            arms: self.arms.map(|mut a| {
                a.schedules = self.schedules.into_iter().collect();
                a
            }),
            torso_recruited: rate(self.torso),
        }
    }
}

/// The paper's success rates for a cell (pick, insertion, overall, %) and what they were
/// measured on.
fn paper_assembly(cell: &crate::tasks::assembly::Workcell) -> ([u32; 3], &'static str) {
    match cell {
        crate::tasks::assembly::Workcell::Icub(_) => ([70, 70, 60], "real iCub, real vision"),
        crate::tasks::assembly::Workcell::Pair(_) => {
            ([81, 98, 95], "two real Staubli arms, real vision")
        }
    }
}

/// Runs the assembly `trials` times (random layouts of `scene` when it has layout ranges and
/// `trials` > 1, else the scene as written), writes the table, the per-trial CSV and the first
/// trial's hand paths into `dir`.
pub fn assembly_report(
    scene: &crate::tasks::scene::Scene,
    cell: &crate::tasks::assembly::Workcell,
    trials: usize,
    seed: u64,
    dir: &ReportDir,
    command: &str,
    done: &(dyn Fn() + Sync),
) -> Result<AssemblySummary> {
    use crate::tasks::assembly::{self, Workcell};
    let params = cell.params();
    let random = trials > 1 && scene.layouts.is_some();
    // Each trial's row goes to disk as its batch ends; only the first trial is kept whole.
    let mut csv = crate::io::AtomicWriter::create(&dir.path("assembly.csv"))?;
    csv.write(ASSEMBLY_CSV_HEADER.as_bytes())?;
    let mut tally = AssemblyTally::default();
    let mut first: Option<assembly::Trial> = None;
    assembly::run_trials(
        scene,
        cell,
        &params,
        trials,
        seed,
        &mut |t| {
            tally.add(&t);
            csv.write(assembly_csv_row(&t).as_bytes())?;
            if first.is_none() {
                first = Some(t);
            }
            Ok(())
        },
        done,
    )?;
    csv.commit()?;
    let s = tally.summary(&scene.name, trials);
    // The first trial's hand paths, top view.
    if let Some(assembly::Trial {
        scene: sc,
        outcome: o,
        ..
    }) = &first
    {
        let sets: Vec<(&str, Vec<(f64, f64)>)> = o
            .steps
            .iter()
            .map(|st| {
                (
                    st.name.as_str(),
                    st.palm_path.iter().map(|p| (p[0], p[1])).collect(),
                )
            })
            .collect();
        let h = sc.hole();
        let f = sc.fuse_center();
        plot::scatter(
            &dir.path("assembly-trial0.svg"),
            "Assembly, trial 0: true hand (and fuse) paths, top view",
            "x (mm)",
            "y (mm)",
            &[
                ("fuse (start)", vec![(f[0], f[1])]),
                ("hole (start)", vec![(h[0], h[1])]),
            ],
            &sets,
        )?;
    }
    let p = &scene.perception;
    let (paper, paper_on) = paper_assembly(cell);
    let story = match cell {
        Workcell::Icub(_) => "The iCub (shipped right arm + torso schema; the left arm by the \
             mirror rule) picks a fuse, pushes the fuse box with the left hand when imagination \
             says the right hand cannot reach it, carries the fuse over the box on a bump path, \
             aligns it with the perception loop and inserts it."
            .to_string(),
        Workcell::Pair(c) => format!(
            "Two Staubli TX90L arms (one shipped links schema: elbow, wrist, TCP), the pusher's \
             base at {:?} mm in the inserter's frame, both grippers kept pointing down (a wrist \
             attractor {:.0} mm above the TCP goal; reached = TCP within 1 mm in the schema and \
             tilt ≤ {} deg). The inserter picks the fuse with the TCP–fuse loop; when imagination \
             says it cannot bring it over the seen hole, the pusher pushes the box toward it by \
             the smallest shift imagination accepts, scheduled against the pick from both arms' \
             anticipated links (together when they keep the {:.1} mm safety margin, twice the \
             schema's largest link error along 40 calibration reaches plus what perception \
             corrects during the motion: the eye's bias and 3σ of its noise; else one after the \
             other). Then the inserter carries the fuse over the box on a bump path, aligns it \
             with the perception loop and inserts it.",
            scene.pusher.as_ref().map(|p| p.base_mm).unwrap_or_default(),
            c.upright.height_mm,
            crate::tasks::assembly::pair::UPRIGHT_TILT_DEG,
            c.safety_mm
        ),
    };
    let mut md = format!(
        "# The fuse-box assembly: {}\n\nCommand: `{command}`\n\n{story} Perception: shared bias \
         {} mm (gradient {} mm/mm), independent noise {} mm per axis; {} trials{}.\n\n\
         Success criteria: pick — the true hand point (palm / TCP) within {} mm of the grasp \
         point of the true fuse; insertion — the true fuse's axis within the hole's clearance \
         ({:.1} mm) of the true hole's centre.\n\n\
         | | pick | insertion | overall | box pushed | mean align loops | mean grasp error | mean insertion error |\n\
         |---|---|---|---|---|---|---|---|\n\
         | ours (simulated perception) | **{:.1} %** | **{:.1} %** | **{:.1} %** | {:.1} % | {:.2} | {:.2} mm | {:.2} mm |\n\
         | paper ({paper_on}) | {} % | {} % | {} % | | | | |\n\n",
        scene.name,
        p.bias_mm,
        p.bias_gradient,
        p.noise_mm,
        trials,
        if random {
            " over random layouts of the scene's ranges"
        } else {
            " on the scene as written"
        },
        params.grasp_tolerance_mm,
        0.5 * (scene.fuse_box.hole_diameter_mm - scene.fuse.diameter_mm),
        100.0 * s.pick,
        100.0 * s.insertion,
        100.0 * s.overall,
        100.0 * s.pushed,
        s.mean_align_loops,
        s.mean_grasp_error_mm,
        s.mean_insertion_error_mm,
        paper[0],
        paper[1],
        paper[2],
    );
    md += &format!(
        "Imagination (the whole plan decided on the schema from one look, before anything \
         moves: reach above the fuse, the push and the other arm for it, the path over the box) \
         predicted success in {:.1} % of the trials and agreed with the executed outcome in \
         {:.1} %.\n\n",
        100.0 * s.predicted,
        100.0 * s.agreement
    );
    if s.torso_recruited > 0.0 {
        md += &format!(
            "The left arm recruited the torso for its push (the arm alone, the torso frozen where \
             the right arm held it, could not reach) in {:.1} % of the trials.\n\n",
            100.0 * s.torso_recruited
        );
    }
    if let Some(a) = &s.arms {
        md += &format!(
            "The arms: schedules {}; executed collisions **{}**; smallest executed clearance \
             {:.1} mm (imagined {:.1} mm); pick and push would have collided run together in {} \
             trials, of which imagination missed **{}**.\n\n",
            a.schedules
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", "),
            a.collisions,
            a.min_executed_mm,
            a.min_predicted_mm,
            a.together_collisions,
            a.missed
        );
    }
    if !s.failures.is_empty() {
        md += "Failures:\n\n";
        for (k, c) in &s.failures {
            md += &format!("- {k}: {c}\n");
        }
    }
    dir.write("assembly.md", &md)?;
    Ok(s)
}

/// One noise level of the success curve.
#[derive(Debug, Clone, serde::Serialize)]
pub struct NoiseRow {
    /// Standard deviation of the independent perception noise per axis (mm).
    pub noise_mm: f64,
    /// Share of this level's trials whose pick succeeded, 0–1.
    pub pick: f64,
    /// Share of this level's trials whose insertion succeeded, 0–1.
    pub insertion: f64,
    /// Share of this level's trials whose pick and insertion both succeeded, 0–1.
    pub overall: f64,
}

/// Success against independent perception noise (the scene's shared bias kept): `trials`
/// random layouts per level; writes assembly-noise.{md,csv,svg} into `dir`.
pub fn assembly_noise_curve(
    scene: &crate::tasks::scene::Scene,
    cell: &crate::tasks::assembly::Workcell,
    noise_mm: &[f64],
    trials: usize,
    seed: u64,
    dir: &ReportDir,
    command: &str,
) -> Result<Vec<NoiseRow>> {
    let params = cell.params();
    let mut rows = Vec::new();
    for &noise in noise_mm {
        let mut s = scene.clone();
        s.perception.noise_mm = noise;
        s.perception.validate()?;
        let mut tally = AssemblyTally::default();
        crate::tasks::assembly::run_trials(
            &s,
            cell,
            &params,
            trials,
            seed,
            &mut |t| {
                tally.add(&t);
                Ok(())
            },
            &|| {},
        )?;
        let t = tally.summary(&s.name, trials);
        rows.push(NoiseRow {
            noise_mm: noise,
            pick: t.pick,
            insertion: t.insertion,
            overall: t.overall,
        });
    }
    let mut csv = Csv::new(&["noise_mm", "pick", "insertion", "overall"]);
    for r in &rows {
        csv.row(&[
            format!("{}", r.noise_mm),
            format!("{:.4}", r.pick),
            format!("{:.4}", r.insertion),
            format!("{:.4}", r.overall),
        ]);
    }
    dir.write("assembly-noise.csv", &csv.finish())?;
    let series = |f: &dyn Fn(&NoiseRow) -> f64| -> Vec<(f64, f64)> {
        rows.iter().map(|r| (r.noise_mm, 100.0 * f(r))).collect()
    };
    plot::lines(
        &dir.path("assembly-noise.svg"),
        &format!(
            "{}: success against perception noise (bias {} mm)",
            scene.name, scene.perception.bias_mm
        ),
        "independent noise per axis (mm)",
        "success (%)",
        &[
            ("pick", series(&|r| r.pick)),
            ("insertion", series(&|r| r.insertion)),
            ("overall", series(&|r| r.overall)),
        ],
        false,
    )?;
    let (paper, paper_on) = paper_assembly(cell);
    let mut md = format!(
        "# Assembly success against perception noise: {}\n\nCommand: `{command}`\n\n\
         {trials} random layouts per level; shared bias {} mm (gradient {} mm/mm); the \
         independent noise per axis varies. Paper ({paper_on}): {} / {} / {} %.\n\n\
         | noise (mm) | pick | insertion | overall |\n|---|---|---|---|\n",
        scene.name,
        scene.perception.bias_mm,
        scene.perception.bias_gradient,
        paper[0],
        paper[1],
        paper[2]
    );
    for r in &rows {
        md += &format!(
            "| {} | {:.1} % | {:.1} % | {:.1} % |\n",
            r.noise_mm,
            100.0 * r.pick,
            100.0 * r.insertion,
            100.0 * r.overall
        );
    }
    dir.write("assembly-noise.md", &md)?;
    Ok(rows)
}

/// The two-robot figures (Fig. 11).
#[derive(Debug, Clone, serde::Serialize)]
pub struct TwoRobotSummary {
    /// Pairs of random goals run.
    pub pairs: usize,
    /// Imagined closest approaches under this predict a collision: twice
    /// `calibration_max_mm` (mm).
    pub safety_mm: f64,
    /// RMSE of the links schema over its points on 20,000 fresh postures of its training
    /// ranges (mm).
    pub link_rmse_mm: f64,
    /// Largest error of the links schema over its points on those postures (mm).
    pub link_max_mm: f64,
    /// Largest link error along the calibration motions (mm).
    pub calibration_max_mm: f64,
    /// Pairs whose links overlap on the true bodies when both arms run at once.
    pub executed_collisions: usize,
    /// Pairs whose imagined closest approach fell under the safety margin.
    pub predicted_collisions: usize,
    /// Pairs that collide run at once but were not predicted to.
    pub false_negatives: usize,
    /// Pairs predicted to collide that do not collide run at once.
    pub false_positives: usize,
    /// False positives as a share of the predicted collisions, 0–1.
    pub false_positive_rate: f64,
    /// Pairs whose kept plan still collides on the true bodies.
    pub collisions_after_replanning: usize,
    /// Each plan kept (by its label) and how many pairs kept it.
    pub plans: Vec<(String, usize)>,
}

/// Two TX90L arms facing each other 1.3 m apart reach random goals in their shared workspace at
/// once; imagination predicts their closest approach through a links schema (points elbow,
/// wrist, tcp), and re-plans by waiting.
pub fn two_robots_report(
    links: &Schema,
    pairs: usize,
    seed: u64,
    dir: &ReportDir,
    command: &str,
    log: &mut dyn FnMut(&str),
) -> Result<TwoRobotSummary> {
    use crate::tasks::two_robots::{self, Robot, TX90_RADII_MM};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    let model = builtin::load("staubli-tx90l")?;
    let chain = Chain::named(model.clone(), "arm")?.with_points(&["elbow", "wrist", "tcp"])?;
    let knowledge = Knowledge::Schema(Box::new(links.clone()));
    let ranges = crate::schema::eval::training_ranges(links);
    let twin = two_robots::tx90_links_twin(&model, &knowledge, ranges.as_deref())?;
    // The shared workspace, the same box in each base frame (mm).
    let shared = crate::babble::Aabb::new([0.45, -0.3, 0.3], [0.85, 0.3, 0.8])?;
    // The schema's error on fresh postures of its training ranges (every point).
    let stats = crate::schema::eval::evaluate(links, &chain, 20_000, seed + 1, None)?;
    let data = babble(
        &chain.with_points(&["tcp"])?,
        &BabbleParams {
            samples: 4000,
            seed,
            noise_mm: 0.0,
            workspace: Some(shared),
            max_draws_per_sample: 1_000_000,
            ranges: ranges.clone(),
        },
    )?;
    // The start, the arm drawn back: of 4,000 random postures of the training ranges, the one
    // whose TCP is nearest (300, 0, 900) mm, above the robot's own side of the cell.
    let free = babble(
        &chain.with_points(&["tcp"])?,
        &BabbleParams {
            samples: 4000,
            seed: seed + 2,
            noise_mm: 0.0,
            workspace: None,
            max_draws_per_sample: 1,
            ranges: ranges.clone(),
        },
    )?;
    let start = (0..free.len())
        .min_by(|&i, &j| {
            let d = |k: usize| {
                let x = free.positions_of(k);
                (x[0] - 0.3).powi(2) + x[1].powi(2) + (x[2] - 0.9).powi(2)
            };
            d(i).total_cmp(&d(j))
        })
        .map(|i| free.joints_of(i).to_vec())
        .ok_or_else(|| Error::Invalid("no start posture".into()))?;
    let mk = |base: Isometry3<f64>| two_robots::tx90(twin.clone(), base, start.clone());
    let a = mk(Isometry3::identity());
    let b = mk(Isometry3::from_parts(
        Translation3::new(1300.0, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
    ));
    let goal = |i: usize, robot: &Robot| {
        let x = data.positions_of(i % data.len());
        let p = robot.base * nalgebra::Point3::new(x[0] * 1e3, x[1] * 1e3, x[2] * 1e3);
        [p.x, p.y, p.z]
    };
    let (tau, steps, dt) = (1.0, 50, 0.01);
    // Calibration: the links schema's largest error along imagined motions of this cell (a
    // separate draw of goals); the safety margin covers both robots' errors at once.
    let calib = 200;
    let errs: Vec<f64> = (0..calib)
        .into_par_iter()
        .map(|k| {
            let mut r = ChaCha8Rng::seed_from_u64(seed * 977 + 1_000_000 + k as u64);
            let g = goal(r.random_range(0..data.len()), &a);
            let (m, _) = a.imagine(&a.start, g, tau, steps)?;
            two_robots::link_error(&a, &m)
        })
        .collect::<Result<_>>()?;
    let calib_max = errs.iter().cloned().fold(0.0, f64::max);
    let safety = 2.0 * calib_max;
    let outcomes: Vec<_> = (0..pairs)
        .into_par_iter()
        .map(|k| {
            let mut r = ChaCha8Rng::seed_from_u64(seed * 31 + k as u64);
            let (ia, ib) = (r.random_range(0..data.len()), r.random_range(0..data.len()));
            let (ga, gb) = (goal(ia, &a), goal(ib, &b));
            let o = two_robots::plan_pair(&a, ga, &b, gb, tau, steps, safety, dt)?;
            Ok((ga, gb, o))
        })
        .collect::<Result<_>>()?;
    let count = |f: &dyn Fn(&two_robots::PairOutcome) -> bool| {
        outcomes.iter().filter(|(_, _, o)| f(o)).count()
    };
    let mut plans: std::collections::BTreeMap<String, usize> = Default::default();
    for (_, _, o) in &outcomes {
        *plans.entry(o.plan.label().to_string()).or_default() += 1;
    }
    let predicted = count(&|o| o.predicted_collision);
    let fp = count(&|o| o.predicted_collision && !o.executed_collision);
    let s = TwoRobotSummary {
        pairs,
        safety_mm: safety,
        link_rmse_mm: stats.rmse_mm,
        link_max_mm: stats.max_mm,
        calibration_max_mm: calib_max,
        executed_collisions: count(&|o| o.executed_collision),
        predicted_collisions: predicted,
        false_negatives: count(&|o| o.executed_collision && !o.predicted_collision),
        false_positives: fp,
        false_positive_rate: fp as f64 / predicted.max(1) as f64,
        collisions_after_replanning: count(&|o| o.replanned_executed_mm < 0.0),
        plans: plans.into_iter().collect(),
    };
    log(&format!(
        "two robots: {} pairs, {} collide if run at once, {} predicted, {} missed, {} after re-planning",
        s.pairs,
        s.executed_collisions,
        s.predicted_collisions,
        s.false_negatives,
        s.collisions_after_replanning
    ));
    let mut csv = Csv::new(&[
        "pair",
        "predicted_mm",
        "executed_mm",
        "predicted_collision",
        "executed_collision",
        "plan",
        "replanned_executed_mm",
    ]);
    for (k, (_, _, o)) in outcomes.iter().enumerate() {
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
    dir.write("two-robots.csv", &csv.finish())?;
    // Fig. 11: the first pair that would collide; TCP paths (top view) and clearance over time.
    if let Some((ga, gb, o)) = outcomes.iter().find(|(_, _, o)| o.executed_collision) {
        let (ma, _) = a.imagine(&a.start, *ga, tau, steps)?;
        let (mb, _) = b.imagine(&b.start, *gb, tau, steps)?;
        let tcp_path = |rob: &Robot, m: &two_robots::Motion| -> Result<Vec<(f64, f64)>> {
            let mut ws = rob.twin.body.workspace();
            m.q.iter()
                .map(|q| {
                    let l = rob.links(q, true, &mut ws)?;
                    Ok((l[3].1[0], l[3].1[1]))
                })
                .collect()
        };
        let mut ws = a.twin.body.workspace();
        let mut q = vec![0.0; a.start.len()];
        ma.at(o.predicted_t_s, &mut q);
        let hit = a.links(&q, true, &mut ws)?[3].1;
        crate::view::two_robots::view(
            &format!("Fig. 11: two TX90L, re-planned: {}", o.plan),
            &model,
            [&a, &b],
            [&o.motions.0, &o.motions.1],
            Some([&ma, &mb]),
        )?
        .write_html(&dir.path("fig11.html"))?;
        plot::scatter(
            &dir.path("fig11-anticipated-paths.svg"),
            "Fig. 11: anticipated TCP paths of two TX90L (top view), predicted collision",
            "x (mm)",
            "y (mm)",
            &[("predicted collision (A's TCP then)", vec![(hit[0], hit[1])])],
            &[
                ("robot A (imagined)", tcp_path(&a, &ma)?),
                ("robot B (imagined)", tcp_path(&b, &mb)?),
            ],
        )?;
        let series = |x: &two_robots::Motion, y: &two_robots::Motion, imagined: bool| {
            let end = x.end_s().max(y.end_s());
            (0..=((end / 0.02).ceil() as usize))
                .map(|i| {
                    let t = (i as f64 * 0.02).min(end);
                    let cut = |m: &two_robots::Motion| {
                        let mut c = m.clone();
                        // A motion frozen at time t: its posture then, held.
                        let mut q = vec![0.0; m.q[0].len()];
                        m.at(t, &mut q);
                        c.q = vec![q];
                        c.delay_s = 0.0;
                        c
                    };
                    let d = two_robots::closest_approach(&a, &cut(x), &b, &cut(y), imagined, 1.0)
                        .map(|v| v.0)
                        .unwrap_or(f64::NAN);
                    (t, d)
                })
                .collect::<Vec<_>>()
        };
        plot::lines(
            &dir.path("fig11-clearance.svg"),
            &format!("Fig. 11: link clearance over time; re-planned: {}", o.plan),
            "t (s)",
            "closest link distance (mm)",
            &[
                ("together, imagined", series(&ma, &mb, true)),
                ("together, executed", series(&ma, &mb, false)),
                (
                    "re-planned, executed",
                    series(&o.motions.0, &o.motions.1, false),
                ),
            ],
            false,
        )?;
    }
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
    md += &s
        .plans
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect::<Vec<_>>()
        .join(", ");
    md += ".\n\nGoal: no false negatives over 1,000 random pairs of goals; the \
           false-positive rate reported.\n";
    dir.write("two-robots.md", &md)?;
    Ok(s)
}

/// One knowledge's row of the planner report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PlannerRow {
    /// What imagination knew of the body: "shipped schema" or "exact kinematics".
    pub knowledge: String,
    /// Random goals planned for.
    pub goals: usize,
    /// How often each means was chosen, and "none".
    pub chosen: Vec<(String, usize)>,
    /// Chosen means whose true end lies more than 5 mm from the goal.
    pub false_accepts: usize,
    /// RMSE of the chosen means' true errors, over the goals with a chosen means (mm).
    pub rmse_mm: f64,
    /// Largest true error of the chosen means (mm).
    pub max_mm: f64,
}

/// The means a reach needs, chosen by imagination (`tasks::planner`), over `goals` random goals
/// in a box around the iCub's hands: with the shipped schema (arms and torso; the stick's hands
/// leave the learnt volume, so it is not offered) and with the exact kinematics (plus a 200 mm
/// stick). Writes planner.{md,csv,svg}.
pub fn planner_report(
    schema: &Schema,
    goals: usize,
    seed: u64,
    dir: &ReportDir,
    command: &str,
) -> Result<Vec<PlannerRow>> {
    use crate::tasks::planner::ReachPlanner;
    let model = builtin::load("icub")?;
    let lo = [-500.0, -450.0, -150.0];
    let hi = [-100.0, 650.0, 250.0];
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let pts: Vec<P3> = (0..goals)
        .map(|_| std::array::from_fn(|k| r.random_range(lo[k]..hi[k])))
        .collect();
    let mut rows = Vec::new();
    let mut csv = Csv::new(&[
        "knowledge",
        "x_mm",
        "y_mm",
        "z_mm",
        "chosen",
        "tried",
        "true_error_mm",
    ]);
    let mut sets: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    // A schema valid everywhere (no learnt box) may hold the stick: its hands stay trusted.
    let learnt_box = crate::schema::eval::training_box_mm(schema);
    let learnt_stick = learnt_box.is_none().then_some(200.0);
    for (name, knowledge, stick) in [
        (
            "shipped schema",
            Knowledge::Schema(Box::new(schema.clone())),
            learnt_stick,
        ),
        ("exact kinematics", Knowledge::Exact, Some(200.0)),
    ] {
        let planner = ReachPlanner::icub(&model, &knowledge, stick, seed)?;
        let out: Vec<(Option<String>, usize, Option<f64>)> = pts
            .par_iter()
            .map(|g| {
                let plan = planner.plan(*g)?;
                let e = planner.executed(&plan, *g)?.map(|(_, e)| e);
                Ok((
                    plan.chosen.map(|c| plan.tried[c].means.describe()),
                    plan.tried.len(),
                    e,
                ))
            })
            .collect::<Result<_>>()?;
        let mut chosen: std::collections::BTreeMap<String, usize> = Default::default();
        for (c, _, _) in &out {
            *chosen
                .entry(c.clone().unwrap_or_else(|| "none".into()))
                .or_default() += 1;
        }
        let errs: Vec<f64> = out.iter().filter_map(|o| o.2).collect();
        let rmse = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
        for (g, (c, n, e)) in pts.iter().zip(&out) {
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
            for (g, (c, _, _)) in pts.iter().zip(&out) {
                let label = c.clone().unwrap_or_else(|| "none".into());
                match sets.iter_mut().find(|s| s.0 == label) {
                    Some(s) => s.1.push((g[1], g[0])),
                    None => sets.push((label, vec![(g[1], g[0])])),
                }
            }
        }
        rows.push(PlannerRow {
            knowledge: name.into(),
            goals,
            chosen: chosen.into_iter().collect(),
            false_accepts: errs.iter().filter(|e| **e > 5.0).count(),
            rmse_mm: rmse,
            max_mm: errs.iter().cloned().fold(0.0, f64::max),
        });
    }
    dir.write("planner.csv", &csv.finish())?;
    let refs: Vec<(&str, Vec<(f64, f64)>)> =
        sets.iter().map(|(k, v)| (k.as_str(), v.clone())).collect();
    plot::scatter(
        &dir.path("planner.svg"),
        "Means chosen by imagination (exact kinematics), top view",
        "y (mm, the robot's right +)",
        "x (mm, forward −)",
        &refs,
        &[],
    )?;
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
    for r in &rows {
        md += &format!(
            "| {} | {} | {:.2} mm | {:.2} mm | {} |\n",
            r.knowledge,
            r.chosen
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", "),
            r.rmse_mm,
            r.max_mm,
            r.false_accepts
        );
    }
    md += if learnt_box.is_some() {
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
    Ok(rows)
}
