//! Acting experiments on the iCub's right arm + torso through the shipped schema, judged on
//! the exact body: the alignment loop (Fig. 8) with its Monte-Carlo success rates at several
//! perception noise levels, bump paths over obstacles (Fig. 10) over random layouts, and the
//! means of a reach chosen by imagination.

use std::sync::Arc;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::Progress;
use super::reach::ReachReportConfig;
use crate::babble::{BabbleParams, babble};
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model, builtin};
use crate::pmp::preset::{Knowledge, Twin};
use crate::pmp::*;
use crate::schema::Schema;
use crate::tasks::align::{AlignOutcome, AlignParams, AlignRig};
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

/// The alignment experiment: the success table and one trial at the test setting (Fig. 8).
pub struct Alignment {
    /// One row per perception level, pooled and single looks.
    pub rows: Vec<AlignRow>,
    /// The iCub's model.
    pub model: Arc<Model>,
    /// The body's joints, in its order.
    pub joints: Vec<String>,
    /// Fig. 8: the hole of the one trial (mm).
    pub hole: P3,
    /// Fig. 8: the trial.
    pub one: AlignOutcome,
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
        let fields = Fields::one_attractor(&rig.twin.body, "r_palm", palm)?;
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

/// The alignment rig of the hand holding the fuse 40 mm below the palm at `q0`.
fn align_rig<'a>(rig: &'a Rig, q0: &[f64]) -> Result<AlignRig<'a>> {
    Ok(AlignRig {
        body: &rig.twin.body,
        hand: &rig.hand,
        grasp_mm: AlignRig::grasp_below(&rig.hand, &rig.twin.body, q0, 40.0)?,
        upright: None,
    })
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
            let a = align_rig(rig, q0)?;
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

/// The alignment experiment: the success table over perception levels and Fig. 8's trial.
pub fn alignment(cfg: &ActReportConfig, schema: &Schema, log: Progress) -> Result<Alignment> {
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
    let a = align_rig(&rig, q0)?;
    let (hole, _) = hole_for(&rig, q0, 40.0, &mut r, cfg.table_z_mm)?;
    let mut eye = Eye::new(&perception, [-300.0, 60.0, 0.0], 7)?;
    let one = a.align(
        q0,
        hole,
        &mut eye,
        perception.noise_mm,
        &AlignParams::default(),
    )?;
    Ok(Alignment {
        rows,
        joints: rig.twin.body.joints.clone(),
        model,
        hole,
        one,
    })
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
pub const REST_GAIN: f64 = 0.01;

/// One layout with a path: where the palm went and how.
pub struct AvoidLayout {
    /// The start of the palm (mm).
    pub start: P3,
    /// Its goal (mm).
    pub goal: P3,
    /// The obstacles in the way.
    pub obstacles: Vec<Shape>,
    /// The path kept.
    pub plan: avoid::PlannedPath,
    /// Its motion, judged on the true body.
    pub executed: avoid::Executed,
    /// Re-plans with a wider margin before it.
    pub replans: usize,
}

/// The obstacle experiment: every layout drawn (`None`: no path), the summary, and what the
/// figures need.
pub struct Avoidance {
    /// The layouts in the order drawn.
    pub layouts: Vec<Option<AvoidLayout>>,
    /// The figures over the layouts with a path.
    pub summary: AvoidSummary,
    /// The path generator's settings.
    pub params: AvoidParams,
    /// The re-planning rule.
    pub replan: avoid::Replan,
    /// The tracking's relaxation.
    pub relax: RelaxParams,
    /// The iCub's model.
    pub model: Arc<Model>,
    /// The learnt body moved.
    pub body: PmpNetwork,
}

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

/// What every layout of the obstacle experiment shares.
struct AvoidRig<'a> {
    cfg: &'a ActReportConfig,
    rig: Rig,
    /// In-box postures whose palm is 30–60 mm above the table.
    low: Vec<(Vec<f64>, P3)>,
    restarts: Vec<Vec<f64>>,
    params: AvoidParams,
    replan: avoid::Replan,
    relax: RelaxParams,
}

impl AvoidRig<'_> {
    /// Layout `i`: its start, goal and obstacles drawn, its path planned and run (`None` when
    /// imagination finds none).
    fn layout(&self, i: usize) -> Result<Option<AvoidLayout>> {
        let (rig, low, table) = (&self.rig, &self.low, self.cfg.table_z_mm);
        let mut r = ChaCha8Rng::seed_from_u64(self.cfg.seed * 7919 + i as u64);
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
        let mut rl = Relaxation::new(&rig.twin.body);
        rl.relax(
            &Fields::one_attractor(&rig.twin.body, "r_palm", start)?,
            q_in,
            &RelaxParams::default(),
            None,
        )?;
        let q0 = rl.posture().to_vec();
        // Imagine the reach first (with restarts): its final posture guides the tracking's
        // redundancy; a goal imagination cannot reach has no path.
        let direct = Fields::one_attractor(&rig.twin.body, "r_palm", goal)?;
        let mut best = Vec::new();
        let (sum, _, _) = rl.relax_with_restarts(
            &direct,
            &q0,
            &RelaxParams::default(),
            &self.restarts,
            &mut best,
        )?;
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
            &self.params,
            &self.replan,
            &joint,
            &self.relax,
        )?
        .map(|p| AvoidLayout {
            start,
            goal,
            obstacles,
            plan: p.plan,
            executed: p.executed,
            replans: p.replans,
        }))
    }
}

fn avoid_summary(layouts: &[Option<AvoidLayout>]) -> AvoidSummary {
    let done: Vec<&AvoidLayout> = layouts.iter().flatten().collect();
    let bumps: Vec<f64> = done
        .iter()
        .map(|d| d.plan.path.legs[0].bump_mm)
        .filter(|h| *h > 0.0)
        .collect();
    let min =
        |f: &dyn Fn(&AvoidLayout) -> f64| done.iter().map(|d| f(d)).fold(f64::INFINITY, f64::min);
    AvoidSummary {
        layouts: layouts.len(),
        replanned: done.iter().filter(|d| d.replans > 0).count(),
        min_model_clearance_mm: min(&|d| d.executed.model_clearance_mm),
        with_path: done.len(),
        straight: done.len() - bumps.len(),
        collisions: done
            .iter()
            .filter(|d| d.executed.true_clearance_mm < 0.0)
            .count(),
        min_true_clearance_mm: min(&|d| d.executed.true_clearance_mm),
        min_planned_clearance_mm: min(&|d| d.plan.clearance_mm),
        mean_bump_mm: bumps.iter().sum::<f64>() / bumps.len().max(1) as f64,
        max_tracking_error_mm: done
            .iter()
            .map(|d| d.executed.tracking_error_mm)
            .fold(0.0, f64::max),
        mean_final_error_mm: done.iter().map(|d| d.executed.final_error_mm).sum::<f64>()
            / done.len().max(1) as f64,
    }
}

/// Bump paths over obstacles (Fig. 10) and the Monte-Carlo count of collisions.
pub fn avoidance(cfg: &ActReportConfig, schema: &Schema, log: Progress) -> Result<Avoidance> {
    let model = builtin::load("icub")?;
    let rig = rig(&model, schema, 4000, cfg.seed + 1)?;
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
    // Start and goal points in the hand's workspace, 30–60 mm above the table.
    let restarts = rig.twin.body.random_postures(10, cfg.seed);
    let a = AvoidRig {
        cfg,
        rig,
        low,
        restarts,
        params: AvoidParams::default(),
        replan: avoid::Replan::default(),
        relax: RelaxParams {
            steps: 100,
            ..Default::default()
        },
    };
    // Draw layouts until `cfg.layouts` of them have a path imagination accepts.
    let mut layouts: Vec<Option<AvoidLayout>> = Vec::new();
    while layouts.iter().flatten().count() < cfg.layouts {
        let from = layouts.len();
        let chunk: Vec<_> = (from..from + 256)
            .into_par_iter()
            .map(|i| a.layout(i))
            .collect::<Result<_>>()?;
        layouts.extend(chunk);
    }
    let mut kept = 0;
    layouts.retain(|l| {
        let keep = kept < cfg.layouts;
        kept += l.is_some() as usize;
        keep
    });
    let s = avoid_summary(&layouts);
    log(&format!(
        "obstacles: {} of {} layouts have a bump path; {} collisions; min true clearance {:.2} mm",
        s.with_path, s.layouts, s.collisions, s.min_true_clearance_mm
    ));
    Ok(Avoidance {
        layouts,
        summary: s,
        params: a.params,
        replan: a.replan,
        relax: a.relax,
        model,
        body: a.rig.twin.body,
    })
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

/// One goal's plan: the means chosen (if any), the means tried, the chosen one's true error
/// (mm).
pub type PlannedGoal = (Option<String>, usize, Option<f64>);

/// The planner experiment.
pub struct Planning {
    /// The goals' box, lower corner (mm, the iCub's root frame).
    pub lo: P3,
    /// Its upper corner (mm).
    pub hi: P3,
    /// The goals (mm).
    pub goals: Vec<P3>,
    /// Per knowledge: its row and each goal's plan.
    pub rows: Vec<(PlannerRow, Vec<PlannedGoal>)>,
    /// The schema was learnt in a box (so it is not offered the stick).
    pub learnt_in_box: bool,
}

/// The means a reach needs, chosen by imagination (`tasks::planner`), over `goals` random goals
/// in a box around the iCub's hands: with the shipped schema (arms and torso; the stick's hands
/// leave the learnt volume, so it is not offered) and with the exact kinematics (plus a 200 mm
/// stick).
pub fn planner(schema: &Schema, goals: usize, seed: u64) -> Result<Planning> {
    use crate::tasks::planner::ReachPlanner;
    let model = builtin::load("icub")?;
    let lo = [-500.0, -450.0, -150.0];
    let hi = [-100.0, 650.0, 250.0];
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let pts: Vec<P3> = (0..goals)
        .map(|_| std::array::from_fn(|k| r.random_range(lo[k]..hi[k])))
        .collect();
    let mut rows = Vec::new();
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
        let out: Vec<PlannedGoal> = pts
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
        let row = PlannerRow {
            knowledge: name.into(),
            goals,
            chosen: chosen.into_iter().collect(),
            false_accepts: errs.iter().filter(|e| **e > 5.0).count(),
            rmse_mm: rmse,
            max_mm: errs.iter().cloned().fold(0.0, f64::max),
        };
        rows.push((row, out));
    }
    Ok(Planning {
        lo,
        hi,
        goals: pts,
        rows,
        learnt_in_box: learnt_box.is_some(),
    })
}
