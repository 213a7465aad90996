//! The relaxation (SPEC §3): `F = K (x_T − x)`, `T = Jᵀ F`, `q̇ = Γ(t) A T`, integrated until
//! equilibrium.
//!
//! In the time-base variable `u = ∫ Γ dt` the flow is `dq/du = A Jᵀ K e`. With `K = L Lᵀ`,
//! `B = Lᵀ J` and `e' = Lᵀ e`, linearised over one step the error obeys `de'/du = −S e'` with
//! `S = B A Bᵀ` (symmetric, one row per goal coordinate). The default integrator
//! ([`Integrator::Exponential`]) integrates that linear flow exactly over each step:
//! `Δq = A Bᵀ φ(S, Δu) e'`, `φ(λ, h) = (1 − e^(−λh)) / λ` — an entire function of S, finite at
//! singularities (φ → h as λ → 0), so no matrix is inverted and a step is stable at any Δu. The
//! explicit Euler step of the original implementation ([`Integrator::Euler`], `φ = Δu`) is kept for
//! comparison; it is stable only for `Δu λ_max < 2`.
//!
//! Stiffness shaping (SPEC §8): with `shaping` on, S is divided by its largest eigenvalue each step,
//! i.e. the stiffness follows the body's current stiffness; K then only sets the field's
//! anisotropy and the weights between goals.
//!
//! Terminal time: Γ diverges at the time base's end, so the last step has `Δu = ∞`. It is taken in
//! substeps of `equilibrium_gain` at that same time until the residual stops changing (the
//! equilibrium: reached, or the body's best when the goal is out of reach). Joint limits are hard
//! stops: a joint the step would carry past a limit is placed at the limit and left out of the
//! rest of the step, whose other joints take up the motion.

// Index loops over several parallel arrays read clearer than zipped iterators in these kernels.
#![allow(clippy::needless_range_loop)]

use std::collections::BTreeMap;

use nalgebra::{DMatrix, DVector};

mod flow;

use super::field::Fields;
use super::network::{NetworkWorkspace, PmpNetwork};
use super::timebase::TimeBase;
use crate::error::{Error, Result};
use crate::io::trajectory::{FORMAT, RobotSource, Sample, TrajectoryFile};

/// What the goal field pulls toward during the motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Guidance {
    /// A virtual target moving from the hand to the goal on the time base's profile,
    /// `x_v = x_0 + ξ(t) (x_T − x_0)` (`ẋ_v = Γ (x_T − x_v)`), which the body tracks; then the
    /// equilibrium phase at the goal. Straight, bell-shaped hand paths whatever the body's
    /// stiffness (SPEC §8; the original implementation's scheme). Default.
    VirtualTarget,
    /// The field pulls at the final goal from the start, `q̇ = Γ A Jᵀ K (x_T − x)`: modes of
    /// `K J A Jᵀ` weaker than the strongest converge late, so the path bends and speeds up at the
    /// end.
    Direct,
}

/// How each step of the relaxation is integrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Integrator {
    /// Exact integration of the linearised flow over each step (default).
    Exponential,
    /// Explicit Euler, the original implementation's scheme (Δu capped at 1 for stability).
    Euler,
}

/// Parameters of one relaxation.
#[derive(Debug, Clone, PartialEq)]
pub struct RelaxParams {
    /// The time base generator: when the motion ends and how Γ(t) grows.
    pub time_base: TimeBase,
    /// Integration steps over the motion (0 … duration).
    pub steps: usize,
    /// At most this many substeps of the terminal step (after the time base has ended).
    pub equilibrium_steps: usize,
    /// Equilibrium: stop once every goal's residual is below this, or changes less than it (mm).
    pub tolerance_mm: f64,
    /// Verdict: reached when every goal's residual is at most this (mm).
    pub reach_tolerance_mm: f64,
    /// Largest motion of any joint in one step (rad): keeps steps where the linearisation holds.
    pub max_joint_step: f64,
    /// Δu of each substep of the terminal step.
    pub equilibrium_gain: f64,
    /// Δu of each step tracking the virtual target.
    pub tracking_gain: f64,
    /// How each step is integrated.
    pub integrator: Integrator,
    /// What the goal field pulls toward during the motion: a virtual target or the goal.
    pub guidance: Guidance,
    /// Stiffness shaping: each step divides `S = B A Bᵀ` by its largest eigenvalue, so the field's
    /// strength follows the body's current stiffness.
    pub shaping: bool,
    /// Admittance shaping near the limits: width of the band (fraction of each joint's range)
    /// in which a joint moving toward its limit yields; 0 turns it off.
    pub limit_band: f64,
    /// Stop with [`Error::DeadlinePassed`] once this instant has passed (checked every few
    /// steps); `None`: no deadline. A service bounds each query's work with it.
    pub deadline: Option<std::time::Instant>,
}

impl Default for RelaxParams {
    fn default() -> Self {
        RelaxParams {
            time_base: TimeBase::MinimumJerk { tau: 1.0 },
            steps: 4,
            equilibrium_steps: 30,
            tolerance_mm: 1e-3,
            reach_tolerance_mm: 1.0,
            max_joint_step: 0.35,
            equilibrium_gain: 1e3,
            tracking_gain: 30.0,
            integrator: Integrator::Exponential,
            guidance: Guidance::VirtualTarget,
            shaping: true,
            limit_band: 0.1,
            deadline: None,
        }
    }
}

impl RelaxParams {
    /// Refuses out-of-range steps, tolerances, gains, joint step or time-base duration.
    pub fn validate(&self) -> Result<()> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let bad = |field: &str, v: String, why: &str| {
            Err(Error::Invalid(format!("relaxation: {field} = {v} {why}")))
        };
        if self.steps == 0 || self.steps > 1_000_000 {
            return bad("steps", self.steps.to_string(), "must be in 1 ..= 1000000");
        }
        let tolerance = |v: f64| pos(v) && v <= MAX_TOLERANCE_MM;
        if !tolerance(self.tolerance_mm) {
            return bad(
                "tolerance_mm",
                format!("{:e}", self.tolerance_mm),
                "must be in (0, 1000] mm",
            );
        }
        if !tolerance(self.reach_tolerance_mm) {
            return bad(
                "reach_tolerance_mm",
                format!("{:e}", self.reach_tolerance_mm),
                "must be in (0, 1000] mm",
            );
        }
        if !pos(self.max_joint_step) {
            return bad(
                "max_joint_step",
                self.max_joint_step.to_string(),
                "must be > 0 (rad)",
            );
        }
        if !pos(self.tracking_gain) {
            return bad(
                "tracking_gain",
                self.tracking_gain.to_string(),
                "must be > 0",
            );
        }
        if !pos(self.equilibrium_gain) {
            return bad(
                "equilibrium_gain",
                self.equilibrium_gain.to_string(),
                "must be > 0",
            );
        }
        if !pos(self.time_base.duration()) {
            return bad(
                "time base duration",
                self.time_base.duration().to_string(),
                "must be > 0 (s)",
            );
        }
        Ok(())
    }
}

/// The most goals one relaxation pulls toward at once.
pub const MAX_ATTRACTORS: usize = 64;

/// Steps between two looks at the clock when a deadline is set.
const DEADLINE_EVERY: usize = 16;

/// The widest tolerance a relaxation takes (mm): beyond it any posture "reaches".
pub const MAX_TOLERANCE_MM: f64 = 1000.0;

/// How a relaxation ended: the goal reached, or equilibrium short of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Every judged goal within [`RelaxParams::reach_tolerance_mm`].
    Reached,
    /// Equilibrium with the goal not reached: the body's best, `residual_mm` away.
    OutOfReach {
        /// The largest judged goal residual (mm).
        residual_mm: f64,
    },
}

/// What a relaxation ended with (the posture stays in the [`Relaxation`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Whether the goal was reached.
    pub verdict: Verdict,
    /// Largest goal residual |x_T − x| in the body model (mm).
    pub residual_mm: f64,
    /// Integration steps taken (motion plus equilibrium substeps).
    pub steps: usize,
}

/// A recorded motion: samples of time, joints and every point's position.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    /// Joints per sample.
    pub dof: usize,
    /// Points per sample.
    pub n_points: usize,
    /// Sample times (s).
    pub t: Vec<f64>,
    /// `dof` values per sample.
    pub q: Vec<f64>,
    /// `3·n_points` values per sample (mm).
    pub x: Vec<f64>,
}

impl Trajectory {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }
    /// Whether nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
    /// The posture of sample `i`.
    pub fn q_at(&self, i: usize) -> &[f64] {
        &self.q[i * self.dof..(i + 1) * self.dof]
    }
    /// The position (mm) of point `p` at sample `i`.
    pub fn point_at(&self, i: usize, p: usize) -> [f64; 3] {
        let o = i * 3 * self.n_points + 3 * p;
        [self.x[o], self.x[o + 1], self.x[o + 2]]
    }
    /// This motion of `net` as the trajectory file, with the robot, how the body knew itself and
    /// the target of each driven point (mm).
    pub fn to_file(
        &self,
        net: &PmpNetwork,
        robot: Option<RobotSource>,
        knowledge: Option<String>,
        targets: &[(String, [f64; 3])],
    ) -> TrajectoryFile {
        let samples = (0..self.len())
            .map(|i| Sample {
                t: self.t[i],
                q_rad: self.q_at(i).to_vec(),
                points_mm: net
                    .points
                    .iter()
                    .enumerate()
                    .map(|(p, name)| {
                        let x = self.point_at(i, p);
                        (name.clone(), [x[0], x[1], x[2]])
                    })
                    .collect(),
            })
            .collect();
        TrajectoryFile {
            format: FORMAT.into(),
            robot,
            knowledge,
            joints: net.joints.clone(),
            points: net.points.clone(),
            targets_mm: targets.iter().cloned().collect(),
            trusted_box_mm: BTreeMap::new(),
            samples,
        }
    }
    /// Empties the trajectory for a motion of `dof` joints and `n_points` points.
    fn restart(&mut self, dof: usize, n_points: usize) {
        self.dof = dof;
        self.n_points = n_points;
        self.t.clear();
        self.q.clear();
        self.x.clear();
    }

    fn push(&mut self, t: f64, q: &[f64], x: &[f64]) {
        self.t.push(t);
        self.q.extend_from_slice(q);
        self.x.extend_from_slice(x);
    }
    fn replace_last(&mut self, t: f64, q: &[f64], x: &[f64]) {
        if self.t.is_empty() {
            return self.push(t, q, x);
        }
        let n = self.t.len() - 1;
        self.t[n] = t;
        self.q[n * self.dof..].copy_from_slice(q);
        let o = n * 3 * self.n_points;
        self.x[o..].copy_from_slice(x);
    }
}

/// The reusable state of relaxations on one network: buffers sized once, so a reach allocates
/// nothing while it runs.
#[derive(Debug, Clone)]
pub struct Relaxation<'n> {
    net: &'n PmpNetwork,
    ws: NetworkWorkspace,
    q: Vec<f64>,
    dq: Vec<f64>,
    stopped: Vec<bool>,
    aeff: Vec<f64>,
    /// Goal points' positions at the start (virtual-target origins).
    start: Vec<f64>,
    e: DVector<f64>,
    b: DMatrix<f64>,
    s: DMatrix<f64>,
    vals: DVector<f64>,
    vecs: DMatrix<f64>,
    c: DVector<f64>,
    w: DVector<f64>,
    a_max: f64,
    /// A restart's start: its posture with the frozen joints where `q0` holds them.
    restart_q: Vec<f64>,
}

impl<'n> Relaxation<'n> {
    /// A relaxation for `net`, its buffers sized for it.
    pub fn new(net: &'n PmpNetwork) -> Relaxation<'n> {
        let n = net.dof();
        Relaxation {
            net,
            ws: net.workspace(),
            q: vec![0.0; n],
            dq: vec![0.0; n],
            stopped: vec![false; n],
            aeff: vec![0.0; n],
            start: Vec::new(),
            e: DVector::zeros(0),
            b: DMatrix::zeros(0, n),
            s: DMatrix::zeros(0, 0),
            vals: DVector::zeros(0),
            vecs: DMatrix::zeros(0, 0),
            c: DVector::zeros(0),
            w: DVector::zeros(0),
            a_max: net.admittance.iter().cloned().fold(0.0, f64::max),
            restart_q: vec![0.0; n],
        }
    }

    /// The network relaxed through.
    pub fn network(&self) -> &PmpNetwork {
        self.net
    }

    /// The posture the last relaxation ended in.
    pub fn posture(&self) -> &[f64] {
        &self.q
    }

    /// Every point's position at the end of the last relaxation (mm), three per point.
    pub fn points(&self) -> &[f64] {
        &self.ws.x
    }

    fn size_for(&mut self, m: usize) {
        if self.e.len() != m {
            let n = self.net.dof();
            self.e = DVector::zeros(m);
            self.b = DMatrix::zeros(m, n);
            self.s = DMatrix::zeros(m, m);
            self.vals = DVector::zeros(m);
            self.vecs = DMatrix::zeros(m, m);
            self.c = DVector::zeros(m);
            self.w = DVector::zeros(m);
            self.start = vec![0.0; m];
        }
    }

    /// Evaluates the network at the current posture; fills e' = Lᵀ e and B = Lᵀ J for the goals
    /// and returns the largest goal residual (mm).
    ///
    /// With `progress` = ξ, each attractor pulls toward its virtual target
    /// `x_start + ξ (x_T − x_start)` instead of x_T; the residual is always to x_T.
    /// With `first`, the goal points' current positions become the virtual targets' origins.
    fn load_goals(&mut self, fields: &Fields, progress: Option<f64>, first: bool) -> Result<f64> {
        self.net.eval(&mut self.ws, &self.q)?;
        let mut worst: f64 = 0.0;
        for (g, a) in fields.attractors.iter().enumerate() {
            let p = a.point;
            if first {
                self.start[3 * g..3 * g + 3].copy_from_slice(&self.ws.x[3 * p..3 * p + 3]);
            }
            let mut err = [0.0; 3];
            let mut res = 0.0;
            let goal = [a.target[0], a.target[1], a.target[2]];
            let virtual_target = match (progress, &a.path) {
                (Some(xi), Some(path)) => {
                    let s = &self.start[3 * g..3 * g + 3];
                    path.point([s[0], s[1], s[2]], goal, xi)
                }
                (Some(xi), None) => {
                    let s = &self.start[3 * g..3 * g + 3];
                    [0, 1, 2].map(|r| s[r] + xi * (goal[r] - s[r]))
                }
                (None, _) => goal,
            };
            for (r, v) in err.iter_mut().enumerate() {
                let x = self.ws.x[3 * p + r];
                *v = virtual_target[r] - x;
                res += (a.target[r] - x).powi(2);
            }
            if a.judged {
                worst = worst.max(res.sqrt());
            }
            // Lᵀ rows: (Lᵀ)[r][k] = L[k][r].
            for r in 0..3 {
                let mut ev = 0.0;
                for (k, v) in err.iter().enumerate() {
                    ev += a.chol[(k, r)] * v;
                }
                self.e[3 * g + r] = ev;
                for c in 0..self.net.dof() {
                    let mut bv = 0.0;
                    for k in 0..3 {
                        bv += a.chol[(k, r)] * self.ws.jac[(3 * p + k, c)];
                    }
                    self.b[(3 * g + r, c)] = bv;
                }
            }
        }
        Ok(worst)
    }

    /// Whether the parameters, the start posture and the number of goals can be relaxed.
    fn check_start(&self, fields: &Fields, q0: &[f64], params: &RelaxParams) -> Result<()> {
        params.validate()?;
        self.net.check_posture(q0)?;
        if fields.attractors.len() > MAX_ATTRACTORS {
            return Err(Error::Invalid(format!(
                "relaxation: {} goals; at most {MAX_ATTRACTORS} (every step decomposes a square \
                 matrix of three rows per goal, so the cost grows with the cube of their number)",
                fields.attractors.len()
            )));
        }
        if fields.attractors.is_empty() {
            return Err(Error::Invalid(
                "relaxation: no goal (attractor) is given".into(),
            ));
        }
        Ok(())
    }

    /// Relaxes from `q0` under `fields`; the final posture stays in [`Relaxation::posture`]. With
    /// `record`, the motion is appended to it (one sample per step, the terminal one at the end
    /// time).
    pub fn relax(
        &mut self,
        fields: &Fields,
        q0: &[f64],
        params: &RelaxParams,
        mut record: Option<&mut Trajectory>,
    ) -> Result<Summary> {
        self.check_start(fields, q0, params)?;
        let m = 3 * fields.attractors.len();
        self.size_for(m);
        self.q.copy_from_slice(q0);
        let tb = &params.time_base;
        let duration = tb.duration();
        if let Some(tr) = record.as_deref_mut() {
            tr.restart(self.net.dof(), self.net.n_points());
        }
        let virtual_target = params.guidance == Guidance::VirtualTarget && tb.is_terminal();
        let xi_start = tb.xi(0.0);
        let mut steps = 0;
        let mut residual;
        let total = params.steps
            + if tb.is_terminal() {
                params.equilibrium_steps
            } else {
                0
            };
        let mut prev = f64::INFINITY;
        let mut k = 0;
        loop {
            let t0 = duration * (k.min(params.steps) as f64) / params.steps as f64;
            let t1 = duration * ((k + 1).min(params.steps) as f64) / params.steps as f64;
            // The virtual target's progress, from 0 at the start (a neural TBG starts at ξ₀ > 0).
            let progress = (virtual_target && k < params.steps)
                .then(|| (tb.xi(t1) - xi_start) / (1.0 - xi_start));
            residual = self.load_goals(fields, progress, k == 0)?;
            if let Some(tr) = record.as_deref_mut() {
                if k <= params.steps {
                    tr.push(t0, &self.q, &self.ws.x);
                } else {
                    tr.replace_last(duration, &self.q, &self.ws.x);
                }
            }
            let terminal = k >= params.steps;
            if k >= total
                || (terminal
                    && (residual < params.tolerance_mm
                        || (prev - residual).abs() < params.tolerance_mm))
            {
                break;
            }
            let du = if virtual_target && k < params.steps {
                // Tracking the virtual target (Γ's role is played by its minimum-jerk motion):
                // a bounded Δu, so weak modes of S (near-singular directions, an unreachable
                // target) do not make the step jump and chatter against the joint stops.
                params.tracking_gain
            } else if k < params.steps {
                tb.gain_integral(t0, t1)
            } else {
                f64::INFINITY
            };
            if k + 1 >= params.steps {
                prev = residual;
            }
            self.field_step(du, params, fields);
            // The step keeps every joint within its limits; the clamp only removes rounding
            // (q + (limit − q) need not equal the limit in floating point).
            for ((q, d), l) in self.q.iter_mut().zip(&self.dq).zip(&self.net.limits) {
                *q = (*q + d).clamp(l.min, l.max);
            }
            steps += 1;
            k += 1;
            if let Some(d) = params.deadline
                && steps % DEADLINE_EVERY == 0
                && std::time::Instant::now() >= d
            {
                return Err(Error::DeadlinePassed);
            }
            if !tb.is_terminal() && k >= params.steps {
                residual = self.load_goals(fields, None, false)?;
                if let Some(tr) = record.as_deref_mut() {
                    tr.push(duration, &self.q, &self.ws.x);
                }
                break;
            }
        }
        let verdict = if residual <= params.reach_tolerance_mm {
            Verdict::Reached
        } else {
            Verdict::OutOfReach {
                residual_mm: residual,
            }
        };
        Ok(Summary {
            verdict,
            residual_mm: residual,
            steps,
        })
    }
}

impl Relaxation<'_> {
    /// [`Relaxation::relax`] from `q0`, then, while the goal is not reached, imagined restarts
    /// from the postures in `restarts` (in order); the posture left behind is the best found.
    /// A frozen joint (admittance 0) keeps `q0`'s value in every restart: it cannot move there.
    /// Returns the best summary, the number of restarts run and the index of the restart whose
    /// posture was kept (`None`: the relaxation from `q0`).
    pub fn relax_with_restarts(
        &mut self,
        fields: &Fields,
        q0: &[f64],
        params: &RelaxParams,
        restarts: &[Vec<f64>],
        best_q: &mut Vec<f64>,
    ) -> Result<(Summary, usize, Option<usize>)> {
        let mut best = self.relax(fields, q0, params, None)?;
        let mut winner = None;
        let past_deadline = || {
            params
                .deadline
                .is_some_and(|d| std::time::Instant::now() >= d)
        };
        best_q.clear();
        best_q.extend_from_slice(&self.q);
        let mut used = 0;
        for (i, r) in restarts.iter().enumerate() {
            if best.verdict == Verdict::Reached {
                break;
            }
            if past_deadline() {
                return Err(Error::DeadlinePassed);
            }
            used += 1;
            if r.len() != q0.len() {
                return Err(Error::Invalid(format!(
                    "restart {i} has {} joint values; the network has {}",
                    r.len(),
                    q0.len()
                )));
            }
            let mut start = std::mem::take(&mut self.restart_q);
            start.resize(q0.len(), 0.0);
            for (k, v) in start.iter_mut().enumerate() {
                *v = if self.net.admittance[k] == 0.0 {
                    q0[k]
                } else {
                    r[k]
                };
            }
            let s = self.relax(fields, &start, params, None);
            self.restart_q = start;
            let s = s?;
            if s.residual_mm < best.residual_mm {
                best = s;
                winner = Some(i);
                best_q.clear();
                best_q.extend_from_slice(&self.q);
            }
        }
        if used > 0 {
            self.q.copy_from_slice(best_q);
            self.net.positions(&mut self.ws, &self.q)?;
        }
        Ok((best, used, winner))
    }
}
