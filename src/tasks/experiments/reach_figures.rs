//! The iCub's reaching figures: Fig. 5d (targets in and outside the workspace), Fig. 5a–c (a
//! mirror-symmetric bimanual reach) and Fig. 7 (the torso recruited for a target the arm alone
//! cannot reach).

use std::sync::Arc;

use super::Progress;
use super::reach::{ReachReportConfig, dist, targets_from};
use crate::body::Body;
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model};
use crate::pmp::batch::{BatchParams, Goal, reach_all};
use crate::pmp::preset::{Arms, Knowledge, Twin};
use crate::pmp::*;
use crate::schema::Schema;

/// Figs. 5d, 5a–c and 7 for the iCub.
pub struct IcubFigures {
    /// Fig. 5d.
    pub fig5d: Fig5d,
    /// Fig. 5a–c.
    pub fig5abc: Fig5abc,
    /// Fig. 7.
    pub fig7: Fig7,
}

/// Fig. 5d: a grid around the workspace, each target's distance to the reachable set and the
/// misses.
pub struct Fig5d {
    /// The grid's corners (mm).
    pub lo: [f64; 3],
    /// The far corner (mm).
    pub hi: [f64; 3],
    /// Targets per axis.
    pub grid: [usize; 3],
    /// True palm positions the distance to the workspace is taken over.
    pub cloud: usize,
    /// Per target: the target (mm), its distance to the workspace, the learnt schema's true
    /// miss and the exact body's (mm).
    pub rows: Vec<([f64; 3], f64, f64, f64)>,
    /// Targets inside the workspace.
    pub inside: usize,
    /// Targets outside it.
    pub outside: usize,
    /// Of those, the ones the exact body ends within 5 mm of their nearest reachable distance.
    pub outside_ok: usize,
}

/// Fig. 5a–c: both hands reach mirror targets at once.
pub struct Fig5abc {
    /// The bimanual body model (the learnt schema, the left arm by the mirror rule).
    pub body: PmpNetwork,
    /// Its motion.
    pub trajectory: Trajectory,
    /// The right hand's target (mm); the left one's is its mirror.
    pub right: [f64; 3],
    /// The left hand's target (mm).
    pub left: [f64; 3],
    /// The relaxation's outcome.
    pub summary: Summary,
    /// Largest left/right joint difference at the end (deg).
    pub asymmetry_deg: f64,
}

/// Fig. 7: the arm alone against the arm with the torso.
pub struct Fig7 {
    /// The target (mm).
    pub target: [f64; 3],
    /// The learnt arm alone (torso frozen), its outcome and motion.
    pub alone: (PmpNetwork, Summary, Trajectory),
    /// The learnt arm with the torso, its outcome and motion.
    pub with_torso: (PmpNetwork, Summary, Trajectory),
    /// True distances from the target at the end: arm alone, arm + torso (mm).
    pub true_mm: (f64, f64),
}

/// Figs. 5d, 5a–c and 7 for the iCub.
pub(super) fn figures_icub(
    cfg: &ReachReportConfig,
    schema: &Schema,
    twin_l: &Twin,
    twin_e: &Twin,
    q0: &[f64],
    log: Progress,
) -> Result<IcubFigures> {
    let model = crate::kinematics::builtin::load(&cfg.robot)?;
    let chain = Chain::named(model.clone(), "right_arm_torso")?.with_points(&["r_palm"])?;
    let params = BatchParams {
        relax: RelaxParams::default(),
        points: vec!["r_palm".into()],
        stiffness: Stiffness::Isotropic(1.0),
        joint_field: JointField::default(),
        restarts: twin_l.body.random_postures(cfg.restarts, 1),
    };
    let fig5d = fig5d(cfg, &chain, twin_l, twin_e, q0, &params)?;
    log(&format!(
        "fig 5d: {} targets, {} inside, {} of {} outside stop within 5 mm of the nearest reachable distance",
        fig5d.rows.len(),
        fig5d.inside,
        fig5d.outside_ok,
        fig5d.outside
    ));
    let rp = RelaxParams {
        steps: 100,
        ..Default::default()
    };
    let fig5abc = fig5abc(&model, schema, &rp)?;
    let fig7 = fig7(
        cfg, &model, &chain, schema, twin_l, twin_e, q0, &params, &rp,
    )?;
    log("figures 5a–c, 5d and 7 run");
    Ok(IcubFigures {
        fig5d,
        fig5abc,
        fig7,
    })
}

/// Fig. 5d: a grid around the workspace; the distance of each target to the reachable set is
/// estimated from a cloud of true palm positions over the whole joint range.
fn fig5d(
    cfg: &ReachReportConfig,
    chain: &Chain,
    twin_l: &Twin,
    twin_e: &Twin,
    q0: &[f64],
    params: &BatchParams,
) -> Result<Fig5d> {
    let cloud = targets_from(chain, cfg.cloud, cfg.seed + 2, None, None)?;
    let cloud: Vec<[f64; 3]> = cloud.iter().map(|g| g.targets[0]).collect();
    let b = cfg.box_mm;
    let lo = [b[0] - 250.0, b[2] - 200.0, b[4] - 150.0];
    let hi = [b[1] + 150.0, b[3] + 250.0, b[5] + 250.0];
    let g = cfg.grid;
    let mut goals = Vec::new();
    for i in 0..g[0] {
        for j in 0..g[1] {
            for k in 0..g[2] {
                let f = |n: usize, m: usize| n as f64 / (m.max(2) - 1) as f64;
                goals.push(Goal {
                    targets: vec![[
                        lo[0] + (hi[0] - lo[0]) * f(i, g[0]),
                        lo[1] + (hi[1] - lo[1]) * f(j, g[1]),
                        lo[2] + (hi[2] - lo[2]) * f(k, g[2]),
                    ]],
                });
            }
        }
    }
    let res_l = reach_all(&twin_l.body, &goals, q0, params)?;
    let res_e = reach_all(&twin_e.body, &goals, q0, params)?;
    // A sharper bound on the distance to the workspace: the best of many imagined restarts.
    let many = BatchParams {
        restarts: twin_e.body.random_postures(100, 7),
        relax: RelaxParams {
            reach_tolerance_mm: 1e-3,
            ..params.relax.clone()
        },
        ..params.clone()
    };
    let res_best = reach_all(&twin_e.body, &goals, q0, &many)?;
    let mut rows = Vec::with_capacity(goals.len());
    let (mut inside, mut outside_ok, mut outside) = (0, 0, 0);
    for (((goal, rl), re), rb) in goals.iter().zip(&res_l).zip(&res_e).zip(&res_best) {
        let t = goal.targets[0];
        let d_ws = cloud
            .iter()
            .map(|c| dist(c, &t))
            .fold(f64::INFINITY, f64::min)
            .min(rb.residual_mm);
        let miss_l = dist(&twin_l.true_positions(&rl.q, &[0])?, &t);
        let miss_e = dist(&twin_e.true_positions(&re.q, &[0])?, &t);
        if d_ws < 1.0 {
            inside += 1;
        } else {
            outside += 1;
            // Graceful: the body stops within 5 mm of the nearest reachable point found.
            if miss_e <= d_ws + 5.0 {
                outside_ok += 1;
            }
        }
        rows.push((t, d_ws, miss_l, miss_e));
    }
    Ok(Fig5d {
        lo,
        hi,
        grid: g,
        cloud: cloud.len(),
        rows,
        inside,
        outside,
        outside_ok,
    })
}

/// Fig. 5a–c: mirror-symmetric bimanual reach with the learnt schema (left arm by the mirror
/// rule).
fn fig5abc(model: &Arc<Model>, schema: &Schema, rp: &RelaxParams) -> Result<Fig5abc> {
    let both = Body::of_model(model)
        .arms(Arms::Both, true)
        .schema(schema.clone())
        .build()?;
    let qb = both.start().to_vec();
    let both = both.twin().body.clone();
    let right = [-300.0, 80.0, 40.0];
    let left = [right[0], -right[1], right[2]];
    let fields = Fields {
        attractors: vec![
            Attractor::new(&both, "r_palm", right, Stiffness::Isotropic(1.0))?,
            Attractor::new(&both, "l_palm", left, Stiffness::Isotropic(1.0))?,
        ],
        joint: JointField::default(),
    };
    let mut traj = Trajectory::default();
    let s = Relaxation::new(&both).relax(&fields, &qb, rp, Some(&mut traj))?;
    let qf = traj.q_at(traj.len() - 1);
    let asym = (0..7)
        .map(|k| (qf[3 + k] - qf[10 + k]).abs())
        .fold(0.0, f64::max)
        .to_degrees();
    Ok(Fig5abc {
        body: both,
        trajectory: traj,
        right,
        left,
        summary: s,
        asymmetry_deg: asym,
    })
}

/// Fig. 7: the box target the arm alone misses by the most, which the torso makes reachable.
#[allow(clippy::too_many_arguments)]
fn fig7(
    cfg: &ReachReportConfig,
    model: &Arc<Model>,
    chain: &Chain,
    schema: &Schema,
    twin_l: &Twin,
    twin_e: &Twin,
    q0: &[f64],
    params: &BatchParams,
    rp: &RelaxParams,
) -> Result<Fig7> {
    let arm_alone = |k: &Knowledge| -> Result<PmpNetwork> {
        let b = Body::of_model(model)
            .arms(Arms::Right, false)
            .knowledge(k)
            .build()?;
        Ok(b.twin().body.clone())
    };
    let alone = arm_alone(&Knowledge::Exact)?;
    let cand = targets_from(chain, 2000, cfg.seed + 3, Some(cfg.aabb()?), None)?;
    let p0 = BatchParams {
        restarts: Vec::new(),
        ..params.clone()
    };
    let res_alone = reach_all(&alone, &cand, q0, &p0)?;
    let res_with = reach_all(&twin_e.body, &cand, q0, &p0)?;
    let pick = res_alone
        .iter()
        .zip(&res_with)
        .enumerate()
        .filter(|(_, (_, w))| w.verdict == Verdict::Reached)
        .max_by(|a, b| a.1.0.residual_mm.total_cmp(&b.1.0.residual_mm))
        .map(|(i, _)| i)
        .ok_or_else(|| Error::Invalid("fig 7: no candidate target".into()))?;
    let target = cand[pick].targets[0];
    let learnt_alone = arm_alone(&Knowledge::Schema(Box::new(schema.clone())))?;
    let f7 = |net: &PmpNetwork| -> Result<(Summary, Trajectory)> {
        let fields = Fields::one_attractor(net, "r_palm", target)?;
        let mut tr = Trajectory::default();
        let s = Relaxation::new(net).relax(&fields, q0, rp, Some(&mut tr))?;
        Ok((s, tr))
    };
    let (s_alone, tr_alone) = f7(&learnt_alone)?;
    let (s_with, tr_with) = f7(&twin_l.body)?;
    let true_alone = dist(
        &twin_l.true_positions(tr_alone.q_at(tr_alone.len() - 1), &[0])?,
        &target,
    );
    let true_with = dist(
        &twin_l.true_positions(tr_with.q_at(tr_with.len() - 1), &[0])?,
        &target,
    );
    Ok(Fig7 {
        target,
        alone: (learnt_alone, s_alone, tr_alone),
        with_torso: (twin_l.body.clone(), s_with, tr_with),
        true_mm: (true_alone, true_with),
    })
}
