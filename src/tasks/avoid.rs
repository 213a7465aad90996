//! Virtual trajectories around obstacles (SPEC §6, the paper's Fig. 10): the path generator
//! chooses a bump's height and placement from the obstacles between start and goal, and the
//! effector tracks the moving point through the relaxation.

use super::geometry::{P3, Shape, dist};
use crate::error::{Error, Result};
use crate::pmp::{
    Attractor, Fields, JointField, PmpNetwork, RelaxParams, Relaxation, Stiffness, Trajectory,
    VirtualPath,
};

/// How paths are chosen and checked.
#[derive(Debug, Clone, PartialEq)]
pub struct AvoidParams {
    /// Radius of the effector (the hand around its point, mm): a collision is the point coming
    /// closer than this to an obstacle.
    pub hand_radius_mm: f64,
    /// Extra distance the planned path keeps beyond the hand's radius (mm): it absorbs the
    /// schema's error and the tracking lag.
    pub margin_mm: f64,
    /// Highest bump the generator may choose (mm).
    pub max_bump_mm: f64,
    /// Direction bumps rise in.
    pub up: P3,
    /// Samples of a path when its clearance is checked.
    pub samples: usize,
}

impl Default for AvoidParams {
    fn default() -> Self {
        AvoidParams {
            hand_radius_mm: 25.0,
            margin_mm: 15.0,
            max_bump_mm: 150.0,
            up: [0.0, 0.0, 1.0],
            samples: 200,
        }
    }
}

/// A chosen path and its predicted clearance (distance beyond the hand's radius, mm).
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedPath {
    /// The virtual trajectory the effector's attractor follows.
    pub path: VirtualPath,
    /// The path's predicted clearance beyond the hand's radius (mm).
    pub clearance_mm: f64,
    /// The obstacles it had to clear (indices).
    pub cleared: Vec<usize>,
}

/// Clearance of a polyline from the obstacles, beyond the hand's radius (mm): a certified
/// lower bound over every segment.
pub fn polyline_clearance(points: &[P3], obstacles: &[Shape], hand_radius_mm: f64) -> f64 {
    let mut best = f64::INFINITY;
    for o in obstacles {
        for w in points.windows(2) {
            best = best.min(o.segment_distance(w[0], w[1], 1.0));
        }
        if points.len() == 1 {
            best = best.min(o.distance(points[0]));
        }
    }
    best - hand_radius_mm
}

fn sample(path: &VirtualPath, start: P3, goal: P3, n: usize) -> Vec<P3> {
    (0..=n)
        .map(|i| path.point(start, goal, i as f64 / n as f64))
        .collect()
}

/// The path from `start` to `goal` (mm): straight when it clears every obstacle by the hand's
/// radius + margin; else the lowest single bump (in `up`) that does, peaking over the obstacles
/// that block the straight path. `None` when no bump up to `max_bump_mm` clears them (or the
/// start or goal itself is too close to an obstacle).
pub fn plan(
    start: P3,
    goal: P3,
    obstacles: &[Shape],
    p: &AvoidParams,
) -> Result<Option<PlannedPath>> {
    for (i, o) in obstacles.iter().enumerate() {
        o.validate(&format!("obstacle {i}"))?;
    }
    if !(p.hand_radius_mm >= 0.0 && p.margin_mm >= 0.0 && p.max_bump_mm > 0.0 && p.samples >= 2) {
        return Err(Error::Invalid(format!(
            "avoidance parameters {p:?}: radius and margin ≥ 0, max bump > 0, samples ≥ 2"
        )));
    }
    let need = p.margin_mm;
    let clear = |path: &VirtualPath| {
        polyline_clearance(
            &sample(path, start, goal, p.samples),
            obstacles,
            p.hand_radius_mm,
        )
    };
    let straight = VirtualPath::straight();
    let c0 = clear(&straight);
    if c0 >= need {
        return Ok(Some(PlannedPath {
            path: straight,
            clearance_mm: c0,
            cleared: Vec::new(),
        }));
    }
    // Ends too close to an obstacle: no path clears it.
    let ends = polyline_clearance(&[start], obstacles, p.hand_radius_mm).min(polyline_clearance(
        &[goal],
        obstacles,
        p.hand_radius_mm,
    ));
    if ends < need {
        return Ok(None);
    }
    // The blocking obstacles, and where along the way they are.
    let line = sample(&straight, start, goal, p.samples);
    let len = dist(start, goal).max(1e-9);
    let mut blocking = Vec::new();
    let mut at = Vec::new();
    for (i, o) in obstacles.iter().enumerate() {
        if polyline_clearance(&line, std::slice::from_ref(o), p.hand_radius_mm) < need {
            blocking.push(i);
            let c = o.center();
            let s = (0..3)
                .map(|k| (c[k] - start[k]) * (goal[k] - start[k]))
                .sum::<f64>()
                / (len * len);
            at.push(s);
        }
    }
    let peak = (at.iter().sum::<f64>() / at.len() as f64).clamp(0.2, 0.8);
    let bump = |h: f64| VirtualPath::bump(h, p.up, peak);
    if clear(&bump(p.max_bump_mm)?) < need {
        return Ok(None);
    }
    // The lowest passing height: a scan, then bisection between the last failure and the first
    // success.
    let step = 5.0;
    let mut lo = 0.0;
    let mut hi = p.max_bump_mm;
    let mut h = step;
    while h < p.max_bump_mm {
        if clear(&bump(h)?) >= need {
            hi = h;
            break;
        }
        lo = h;
        h += step;
    }
    for _ in 0..20 {
        let mid = 0.5 * (lo + hi);
        if clear(&bump(mid)?) >= need {
            hi = mid
        } else {
            lo = mid
        }
    }
    let path = bump(hi)?;
    Ok(Some(PlannedPath {
        clearance_mm: clear(&path),
        path,
        cleared: blocking,
    }))
}

/// An executed path: the recorded motion and the effector's clearance along it.
#[derive(Debug, Clone, PartialEq)]
pub struct Executed {
    /// The recorded motion through the body model.
    pub trajectory: Trajectory,
    /// The effector's path through the body model (mm).
    pub model_path: Vec<P3>,
    /// The effector's true path (the exact twin at every recorded posture, mm).
    pub true_path: Vec<P3>,
    /// Clearance of the true path beyond the hand's radius (mm); < 0 is a collision.
    pub true_clearance_mm: f64,
    /// The same through the body model: what imagination predicts (mm).
    pub model_clearance_mm: f64,
    /// Distance of the final effector from the goal in the body model (mm).
    pub model_residual_mm: f64,
    /// Largest distance between the true effector and the virtual target (mm).
    pub tracking_error_mm: f64,
    /// True distance of the final effector from the goal (mm).
    pub final_error_mm: f64,
}

/// Relaxes `body` from `q0` with its `point` tracking `path` to `goal` under the joint field
/// `joint` (e.g. a pull toward the goal posture imagination found), and judges the motion on
/// `truth` (same joints and points).
#[allow(clippy::too_many_arguments)]
pub fn execute(
    body: &PmpNetwork,
    truth: &PmpNetwork,
    point: &str,
    q0: &[f64],
    goal: P3,
    path: &VirtualPath,
    obstacles: &[Shape],
    hand_radius_mm: f64,
    joint: &JointField,
    relax: &RelaxParams,
) -> Result<Executed> {
    let fields = Fields {
        attractors: vec![
            Attractor::new(body, point, goal, Stiffness::Isotropic(1.0))?.along(path.clone())?,
        ],
        joint: joint.clone(),
    };
    let mut r = Relaxation::new(body);
    let mut tr = Trajectory::default();
    r.relax(&fields, q0, relax, Some(&mut tr))?;
    let p = body.point_index(point)?;
    let pt = truth.point_index(point)?;
    let mut ws = truth.workspace();
    let mut true_path = Vec::with_capacity(tr.len());
    let mut model_path = Vec::with_capacity(tr.len());
    for i in 0..tr.len() {
        truth.positions(&mut ws, tr.q_at(i))?;
        true_path.push([ws.x[3 * pt], ws.x[3 * pt + 1], ws.x[3 * pt + 2]]);
        model_path.push(tr.point_at(i, p));
    }
    let start = model_path[0];
    let duration = relax.time_base.duration();
    let mut tracking: f64 = 0.0;
    for (i, t) in tr.t.iter().enumerate() {
        let xi = if duration.is_finite() && duration > 0.0 {
            relax.time_base.xi(t.min(duration))
        } else {
            1.0
        };
        tracking = tracking.max(dist(true_path[i], path.point(start, goal, xi)));
    }
    Ok(Executed {
        true_clearance_mm: polyline_clearance(&true_path, obstacles, hand_radius_mm),
        model_clearance_mm: polyline_clearance(&model_path, obstacles, hand_radius_mm),
        model_residual_mm: dist(*model_path.last().expect("a recorded motion"), goal),
        tracking_error_mm: tracking,
        final_error_mm: dist(*true_path.last().expect("a recorded motion"), goal),
        trajectory: tr,
        model_path,
        true_path,
    })
}

/// How [`plan_imagined`] re-plans: while the imagined effector comes closer than
/// `clearance_mm` to an obstacle (beyond the hand's radius), the path is planned again with
/// `widen_mm` more margin, at most `max_replans` times.
#[derive(Debug, Clone, PartialEq)]
pub struct Replan {
    /// The imagined clearance a path must keep (mm): the schema's error allowance.
    pub clearance_mm: f64,
    /// Margin added at each re-plan (mm).
    pub widen_mm: f64,
    /// Re-plans at most.
    pub max_replans: usize,
}

impl Default for Replan {
    fn default() -> Self {
        Replan {
            clearance_mm: 5.0,
            widen_mm: 10.0,
            max_replans: 3,
        }
    }
}

/// A path imagination accepted: the plan, its motion (imagined on the body model and judged
/// on the truth), and the re-plans it took.
#[derive(Debug, Clone, PartialEq)]
pub struct ImaginedPath {
    /// The path kept.
    pub plan: PlannedPath,
    /// Its motion, and the clearances along it.
    pub executed: Executed,
    /// How many times it was planned again with a wider margin.
    pub replans: usize,
}

/// Plans a path from `start` to `goal` around `obstacles`, imagines its motion ([`execute`]
/// from `q0`), and re-plans with a wider margin while the imagined effector comes too close
/// ([`Replan`]). `None`: no path clears the obstacles, the tracking does not get to the goal in
/// the body model (beyond `relax.reach_tolerance_mm`), or no re-plan keeps the clearance.
#[allow(clippy::too_many_arguments)]
pub fn plan_imagined(
    body: &PmpNetwork,
    truth: &PmpNetwork,
    point: &str,
    q0: &[f64],
    start: P3,
    goal: P3,
    obstacles: &[Shape],
    params: &AvoidParams,
    replan: &Replan,
    joint: &JointField,
    relax: &RelaxParams,
) -> Result<Option<ImaginedPath>> {
    for k in 0..=replan.max_replans {
        let p = AvoidParams {
            margin_mm: params.margin_mm + replan.widen_mm * k as f64,
            ..params.clone()
        };
        let Some(plan) = plan(start, goal, obstacles, &p)? else {
            return Ok(None);
        };
        let executed = execute(
            body,
            truth,
            point,
            q0,
            goal,
            &plan.path,
            obstacles,
            params.hand_radius_mm,
            joint,
            relax,
        )?;
        if executed.model_residual_mm > relax.reach_tolerance_mm {
            return Ok(None);
        }
        if executed.model_clearance_mm >= replan.clearance_mm {
            return Ok(Some(ImaginedPath {
                plan,
                executed,
                replans: k,
            }));
        }
    }
    Ok(None)
}
