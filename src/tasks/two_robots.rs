//! Two robots in one workspace (SPEC §6, the paper's Fig. 11): each motion is imagined on the
//! robot's body schema, the anticipated links of both robots are checked against each other over
//! time (capsule distances), and a predicted collision is re-planned by waiting (one robot goes
//! first, then the other). The executed motions (the same joint trajectories on the true bodies)
//! tell whether imagination was right.
//!
//! A robot's links are capsules: the column (base to shoulder), the upper arm (shoulder to
//! elbow), the forearm (elbow to wrist) and the hand with its tool (wrist to TCP). The schema
//! gives the elbow, the wrist and the TCP; the column is fixed in the base frame.

use nalgebra::{Isometry3, Point3};

use super::geometry::{P3, segment_segment_closest};
use crate::error::{Error, Result};
use crate::pmp::preset::Twin;
use crate::pmp::*;

/// Link radii (mm): column, upper arm, forearm, hand + tool.
pub const TX90_RADII_MM: [f64; 4] = [160.0, 100.0, 80.0, 60.0];

/// One robot of the cell.
pub struct Robot {
    /// Learnt body with the points elbow, wrist, tcp (in this order) and its exact twin.
    pub twin: Twin,
    /// World ← base.
    pub base: Isometry3<f64>,
    /// Top of the column in the base frame (mm).
    pub shoulder_mm: P3,
    /// Link radii (mm): column, upper arm, forearm, hand + tool.
    pub radii_mm: [f64; 4],
    /// The start posture (rad).
    pub start: Vec<f64>,
}

/// A motion over time: postures sampled uniformly from `delay_s` to `delay_s + tau_s`; before
/// the robot holds the first, after it holds the last.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    /// When the motion starts (s).
    pub delay_s: f64,
    /// How long it takes (s).
    pub tau_s: f64,
    /// The posture samples, start to end.
    pub q: Vec<Vec<f64>>,
}

impl Motion {
    /// When the motion ends (s).
    pub fn end_s(&self) -> f64 {
        self.delay_s + self.tau_s
    }

    /// The posture at time `t` (linear between samples).
    pub fn at(&self, t: f64, out: &mut [f64]) {
        let n = self.q.len();
        let s = ((t - self.delay_s) / self.tau_s).clamp(0.0, 1.0) * (n - 1) as f64;
        let i = (s.floor() as usize).min(n - 1);
        let j = (i + 1).min(n - 1);
        let f = s - i as f64;
        for (k, o) in out.iter_mut().enumerate() {
            *o = self.q[i][k] + f * (self.q[j][k] - self.q[i][k]);
        }
    }
}

impl Robot {
    /// The world capsules (a, b, radius) at posture `q`, through the schema (`imagined`) or the
    /// true body.
    pub fn links(
        &self,
        q: &[f64],
        imagined: bool,
        ws: &mut crate::pmp::network::NetworkWorkspace,
    ) -> Result<[(P3, P3, f64); 4]> {
        let net = if imagined {
            &self.twin.body
        } else {
            &self.twin.truth
        };
        net.positions(ws, q)?;
        let w = |p: P3| {
            let v = self.base * Point3::new(p[0], p[1], p[2]);
            [v.x, v.y, v.z]
        };
        let pt = |k: usize| [ws.x[3 * k], ws.x[3 * k + 1], ws.x[3 * k + 2]];
        let (elbow, wrist, tcp) = (w(pt(0)), w(pt(1)), w(pt(2)));
        let shoulder = w(self.shoulder_mm);
        let floor = w([0.0, 0.0, 0.0]);
        let r = self.radii_mm;
        Ok([
            (floor, shoulder, r[0]),
            (shoulder, elbow, r[1]),
            (elbow, wrist, r[2]),
            (wrist, tcp, r[3]),
        ])
    }

    /// Imagines reaching `goal_world` (the TCP, mm) from `q0` in `tau_s`, sampled `steps` times.
    pub fn imagine(
        &self,
        q0: &[f64],
        goal_world: P3,
        tau_s: f64,
        steps: usize,
    ) -> Result<(Motion, Verdict)> {
        let g = self.base.inverse_transform_point(&Point3::new(
            goal_world[0],
            goal_world[1],
            goal_world[2],
        ));
        let net = &self.twin.body;
        let fields = Fields::one_attractor(net, "tcp", [g.x, g.y, g.z])?;
        let mut r = Relaxation::new(net);
        let mut tr = Trajectory::default();
        let params = RelaxParams {
            time_base: TimeBase::minimum_jerk(tau_s)?,
            steps,
            ..Default::default()
        };
        let s = r.relax(&fields, q0, &params, Some(&mut tr))?;
        let q = (0..tr.len()).map(|i| tr.q_at(i).to_vec()).collect();
        Ok((
            Motion {
                delay_s: 0.0,
                tau_s,
                q,
            },
            s.verdict,
        ))
    }
}

/// The closest approach of two robots' links over their motions: the smallest distance between
/// capsule surfaces (mm; < 0 is interpenetration), when (s), and the closest points on the
/// surfaces of `a`'s and `b`'s links (world, mm).
pub fn closest_approach(
    a: &Robot,
    ma: &Motion,
    b: &Robot,
    mb: &Motion,
    imagined: bool,
    dt_s: f64,
) -> Result<(f64, f64, P3, P3)> {
    if dt_s.is_nan() || dt_s <= 0.0 {
        return Err(Error::Invalid(format!(
            "time step {dt_s} s must be positive"
        )));
    }
    let end = ma.end_s().max(mb.end_s());
    let (mut qa, mut qb) = (vec![0.0; a.start.len()], vec![0.0; b.start.len()]);
    let (mut wa, mut wb) = (a.twin.body.workspace(), b.twin.body.workspace());
    let (mut wta, mut wtb) = (a.twin.truth.workspace(), b.twin.truth.workspace());
    let mut best = (f64::INFINITY, 0.0, [0.0; 3], [0.0; 3]);
    let n = (end / dt_s).ceil() as usize;
    for i in 0..=n {
        let t = (i as f64 * dt_s).min(end);
        ma.at(t, &mut qa);
        mb.at(t, &mut qb);
        let la = a.links(&qa, imagined, if imagined { &mut wa } else { &mut wta })?;
        let lb = b.links(&qb, imagined, if imagined { &mut wb } else { &mut wtb })?;
        for (p0, p1, ra) in &la {
            for (q0, q1, rb) in &lb {
                let (axes, pa, pb) = segment_segment_closest(*p0, *p1, *q0, *q1);
                let d = axes - ra - rb;
                if d < best.0 {
                    // From the axes out to the surfaces, along the line joining them.
                    let u = if axes > 0.0 {
                        [0, 1, 2].map(|k| (pb[k] - pa[k]) / axes)
                    } else {
                        [0.0; 3]
                    };
                    best = (
                        d,
                        t,
                        [0, 1, 2].map(|k| pa[k] + ra * u[k]),
                        [0, 1, 2].map(|k| pb[k] - rb * u[k]),
                    );
                }
            }
        }
    }
    Ok(best)
}

/// How a pair of motions is scheduled after imagining them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PairPlan {
    /// Both move at once: no collision predicted.
    Together,
    /// B waits until A has arrived.
    AFirst,
    /// A waits until B has arrived.
    BFirst,
    /// B does not move.
    BStays,
}

impl PairPlan {
    /// The plan's name in tables and files.
    pub fn label(self) -> &'static str {
        match self {
            PairPlan::Together => "together",
            PairPlan::AFirst => "a first",
            PairPlan::BFirst => "b first",
            PairPlan::BStays => "b stays",
        }
    }
}

impl std::fmt::Display for PairPlan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

/// What imagination decided for a pair of motions, and what happened.
#[derive(Debug, Clone, PartialEq)]
pub struct PairOutcome {
    /// Imagined closest approach of the original plan (both at once), and its time.
    pub predicted_mm: f64,
    /// The time of that closest approach (s).
    pub predicted_t_s: f64,
    /// The same motions on the true bodies.
    pub executed_mm: f64,
    /// Whether imagination predicted a collision: a closest approach under the safety distance.
    pub predicted_collision: bool,
    /// Whether the true bodies collided: their links overlapped.
    pub executed_collision: bool,
    /// The plan kept.
    pub plan: PairPlan,
    /// True closest approach of the kept plan.
    pub replanned_executed_mm: f64,
    /// The kept plan's motions of robot A and robot B.
    pub motions: (Motion, Motion),
}

/// Imagines both reaches at once; on a predicted collision (closest approach under
/// `safety_mm`) re-plans by waiting: A first, then B first; else B stays.
#[allow(clippy::too_many_arguments)]
pub fn plan_pair(
    a: &Robot,
    goal_a: P3,
    b: &Robot,
    goal_b: P3,
    tau_s: f64,
    steps: usize,
    safety_mm: f64,
    dt_s: f64,
) -> Result<PairOutcome> {
    let (ma, _) = a.imagine(&a.start, goal_a, tau_s, steps)?;
    let (mb, _) = b.imagine(&b.start, goal_b, tau_s, steps)?;
    let (p, pt, ..) = closest_approach(a, &ma, b, &mb, true, dt_s)?;
    let (e, ..) = closest_approach(a, &ma, b, &mb, false, dt_s)?;
    let predicted_collision = p < safety_mm;
    let mut plan = (PairPlan::Together, ma.clone(), mb.clone());
    if predicted_collision {
        let mut options = Vec::new();
        let mut b_later = mb.clone();
        b_later.delay_s = ma.end_s();
        options.push((PairPlan::AFirst, ma.clone(), b_later));
        let mut a_later = ma.clone();
        a_later.delay_s = mb.end_s();
        options.push((PairPlan::BFirst, a_later, mb.clone()));
        let still = Motion {
            delay_s: 0.0,
            tau_s,
            q: vec![b.start.clone()],
        };
        options.push((PairPlan::BStays, ma.clone(), still));
        for (name, x, y) in options {
            let (d, ..) = closest_approach(a, &x, b, &y, true, dt_s)?;
            if d >= safety_mm || name == PairPlan::BStays {
                plan = (name, x, y);
                break;
            }
        }
    }
    let (re, ..) = closest_approach(a, &plan.1, b, &plan.2, false, dt_s)?;
    Ok(PairOutcome {
        predicted_mm: p,
        predicted_t_s: pt,
        executed_mm: e,
        predicted_collision,
        executed_collision: e < 0.0,
        plan: plan.0,
        replanned_executed_mm: re,
        motions: (plan.1, plan.2),
    })
}

/// The largest distance between the imagined and the true link points (elbow, wrist, TCP) over
/// a motion's samples (mm): the schema's error where the cell works.
pub fn link_error(robot: &Robot, m: &Motion) -> Result<f64> {
    let mut wb = robot.twin.body.workspace();
    let mut wt = robot.twin.truth.workspace();
    let mut worst: f64 = 0.0;
    for q in &m.q {
        let a = robot.links(q, true, &mut wb)?;
        let b = robot.links(q, false, &mut wt)?;
        for k in 1..4 {
            worst = worst.max(super::geometry::dist(a[k].1, b[k].1));
        }
    }
    Ok(worst)
}

/// The links body of a Staubli TX90L (points elbow, wrist, tcp) known by `knowledge` (the
/// description, or a schema of those points), beside its description, both limited to `ranges`
/// when given (a schema's training ranges: where it was learnt). Each arm of a two-TX90L cell
/// is one.
pub fn tx90_links_twin(
    model: &std::sync::Arc<crate::kinematics::Model>,
    knowledge: &crate::pmp::preset::Knowledge,
    ranges: Option<&[crate::kinematics::Limits]>,
) -> Result<Twin> {
    const POINTS: [&str; 3] = ["elbow", "wrist", "tcp"];
    if let crate::pmp::preset::Knowledge::Schema(links) = knowledge
        && links.points() != POINTS
    {
        return Err(Error::Invalid(format!(
            "a two-arm cell needs a schema of the points elbow, wrist, tcp (this one: {})",
            links.points().join(", ")
        )));
    }
    let chain = crate::kinematics::Chain::named(model.clone(), "arm")?.with_points(&POINTS)?;
    let mut twin = crate::pmp::preset::chain_twin(&chain, knowledge)?;
    if let Some(r) = ranges {
        twin.body.restrict_limits(r)?;
        twin.truth.restrict_limits(r)?;
    }
    Ok(twin)
}

/// A TX90L arm of `twin` at `base` (world ← base), starting at `start`: its column top 478 mm
/// above the base, its links [`TX90_RADII_MM`] thick.
pub fn tx90(twin: Twin, base: Isometry3<f64>, start: Vec<f64>) -> Robot {
    Robot {
        twin,
        base,
        shoulder_mm: [0.0, 0.0, 478.0],
        radii_mm: TX90_RADII_MM,
        start,
    }
}
