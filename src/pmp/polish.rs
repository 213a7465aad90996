//! The last micrometre: a Levenberg–Marquardt polish of a relaxation's end posture on the same
//! network, within the joint limits.
//!
//! The relaxation (`relax`) generates the motion; near its equilibrium the flow slows as the
//! residual shrinks (its rate is the body's stiffness along each mode), so the last micrometres
//! take many substeps. The polish takes over there: it minimises `½ Σ |x_T − x|²` over the
//! pulled points with damped Gauss–Newton steps `(JᵀJ + λ diag(JᵀJ) + μ I) δ = Jᵀ e`, using the
//! network's own Jacobian (the description's, or a learnt schema's), which converge
//! quadratically once close. A joint at a limit whose gradient pushes it outward is left out of
//! the step (an active set), and every step is projected onto the limits, so the posture never
//! leaves them. A step is kept only when it lowers the cost; a rejected one raises λ toward a
//! short gradient step.
//!
//! The scratch state (two workspaces, the normal equations) is sized once per network: a polish
//! allocates nothing.

// Index loops over several parallel arrays read clearer than zipped iterators in these kernels.
#![allow(clippy::needless_range_loop)]

use super::field::Fields;
use super::network::{NetworkWorkspace, PmpNetwork};
use crate::error::{Error, Result};

/// How a polish runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolishParams {
    /// Stop once every pulled point is within this of its target (mm).
    pub tolerance_mm: f64,
    /// At most this many steps, kept or rejected.
    pub max_iterations: usize,
}

impl Default for PolishParams {
    fn default() -> Self {
        PolishParams {
            tolerance_mm: 1e-3,
            max_iterations: 40,
        }
    }
}

impl PolishParams {
    /// Refuses a tolerance that is not a positive finite number, or no iteration.
    pub fn validate(&self) -> Result<()> {
        if !(self.tolerance_mm.is_finite() && self.tolerance_mm > 0.0) {
            return Err(Error::Invalid(format!(
                "polish: tolerance_mm = {:e} must be a finite number > 0",
                self.tolerance_mm
            )));
        }
        if self.max_iterations == 0 || self.max_iterations > 10_000 {
            return Err(Error::Invalid(format!(
                "polish: max_iterations = {} must be in 1 ..= 10000",
                self.max_iterations
            )));
        }
        Ok(())
    }
}

/// How a polish ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolishSummary {
    /// The largest pulled point's distance from its target at the end (mm).
    pub worst_mm: f64,
    /// Steps tried (kept or rejected).
    pub iterations: usize,
}

/// How a search toward a rest posture within the null space runs
/// ([`Polisher::rest_in_null_space`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NullSpaceParams {
    /// How far one step may move any joint (rad).
    pub max_step_rad: f64,
    /// At most this many steps.
    pub max_iterations: usize,
}

impl Default for NullSpaceParams {
    /// Steps short enough that the polish after each starts within its quadratic range, and
    /// enough of them to settle a posture that starts far from the rest posture.
    fn default() -> Self {
        NullSpaceParams {
            max_step_rad: 0.2,
            max_iterations: 30,
        }
    }
}

/// The null-space search stops once its projected step is below this on every joint (rad).
const NULL_STOP_RAD: f64 = 1e-5;

/// The damping's bounds: below the lower, steps are Gauss–Newton; past the upper, the polish
/// has stalled (no short step lowers the cost).
const LAMBDA_MIN: f64 = 1e-9;
const LAMBDA_MAX: f64 = 1e8;

/// Reusable scratch state of polishes on one network.
#[derive(Debug, Clone)]
pub struct Polisher<'n> {
    net: &'n PmpNetwork,
    cur: NetworkWorkspace,
    try_ws: NetworkWorkspace,
    q_try: Vec<f64>,
    /// The joints a step moves (free to move, not pressed against a limit).
    free: Vec<bool>,
    /// JᵀJ (n × n, row-major) and its damped copy, factored in place.
    jtj: Vec<f64>,
    a: Vec<f64>,
    /// Jᵀ e.
    g: Vec<f64>,
    /// The step.
    step: Vec<f64>,
    /// The null-space search's wish (toward the rest posture), and its trial posture.
    wish: Vec<f64>,
    q_null: Vec<f64>,
}

impl<'n> Polisher<'n> {
    /// A polisher for `net`, its buffers sized for it.
    pub fn new(net: &'n PmpNetwork) -> Polisher<'n> {
        let n = net.dof();
        Polisher {
            net,
            cur: net.workspace(),
            try_ws: net.workspace(),
            q_try: vec![0.0; n],
            free: vec![false; n],
            jtj: vec![0.0; n * n],
            a: vec![0.0; n * n],
            g: vec![0.0; n],
            step: vec![0.0; n],
            wish: vec![0.0; n],
            q_null: vec![0.0; n],
        }
    }

    /// Every point's position at the end of the last polish (mm), three per point.
    pub fn points(&self) -> &[f64] {
        &self.cur.x
    }

    /// Polishes `q` (within the limits) toward the attractors' targets of `fields`; `q` is left
    /// holding the best posture found. Frozen joints (admittance 0) keep their values.
    pub fn polish(
        &mut self,
        fields: &Fields,
        q: &mut [f64],
        params: &PolishParams,
    ) -> Result<PolishSummary> {
        params.validate()?;
        self.net.check_posture(q)?;
        self.net.eval(&mut self.cur, q)?;
        let (mut cost, mut worst) = cost_of(fields, &self.cur.x);
        let mut lambda = 1e-3;
        let mut iterations = 0;
        let mut moved = true;
        while worst > params.tolerance_mm && iterations < params.max_iterations {
            iterations += 1;
            if moved && !self.normal_equations(fields, q) {
                break;
            }
            moved = false;
            if !self.solve_step(lambda) {
                lambda *= 10.0;
                if lambda > LAMBDA_MAX {
                    break;
                }
                continue;
            }
            for (k, l) in self.net.limits.iter().enumerate() {
                self.q_try[k] = if self.free[k] {
                    (q[k] + self.step[k]).clamp(l.min, l.max)
                } else {
                    q[k]
                };
            }
            self.net.eval(&mut self.try_ws, &self.q_try)?;
            let (c, w) = cost_of(fields, &self.try_ws.x);
            if c < cost {
                q.copy_from_slice(&self.q_try);
                std::mem::swap(&mut self.cur, &mut self.try_ws);
                (cost, worst) = (c, w);
                moved = true;
                lambda = (lambda / 3.0).max(LAMBDA_MIN);
            } else {
                lambda *= 4.0;
                if lambda > LAMBDA_MAX {
                    break;
                }
            }
        }
        Ok(PolishSummary {
            worst_mm: worst,
            iterations,
        })
    }

    /// Fills JᵀJ and Jᵀe over the attractors' rows at the current posture, and which joints the
    /// step moves; `false` when none can move.
    fn normal_equations(&mut self, fields: &Fields, q: &[f64]) -> bool {
        let n = self.net.dof();
        let jac = &self.cur.jac;
        let x = &self.cur.x;
        self.jtj.iter_mut().for_each(|v| *v = 0.0);
        self.g.iter_mut().for_each(|v| *v = 0.0);
        for a in &fields.attractors {
            for r in 0..3 {
                let row = 3 * a.point + r;
                let e = a.target[r] - x[row];
                for i in 0..n {
                    let ji = jac[(row, i)];
                    self.g[i] += ji * e;
                    for j in i..n {
                        self.jtj[i * n + j] += ji * jac[(row, j)];
                    }
                }
            }
        }
        let mut any = false;
        for (k, l) in self.net.limits.iter().enumerate() {
            // Pressed against a limit: the descent direction Jᵀe points out of the range.
            let pressed = (q[k] <= l.min && self.g[k] < 0.0) || (q[k] >= l.max && self.g[k] > 0.0);
            self.free[k] = self.net.admittance[k] > 0.0 && !pressed;
            any |= self.free[k];
        }
        any
    }

    /// Solves the damped normal equations over the free joints; the step lands in `step` (zero
    /// on the others). `false` when the damped matrix is not positive definite.
    fn solve_step(&mut self, lambda: f64) -> bool {
        let n = self.net.dof();
        let scale = (0..n)
            .filter(|&i| self.free[i])
            .map(|i| self.jtj[i * n + i])
            .fold(0.0, f64::max);
        for i in 0..n {
            for j in 0..n {
                let (lo, hi) = (i.min(j), i.max(j));
                self.a[i * n + j] = if self.free[i] && self.free[j] {
                    self.jtj[lo * n + hi]
                } else {
                    0.0
                };
            }
            let d = if self.free[i] {
                self.jtj[i * n + i]
            } else {
                0.0
            };
            // Marquardt's scaling, and a floor so a joint the points do not feel stays put.
            self.a[i * n + i] = if self.free[i] {
                d + lambda * d + 1e-12 * scale.max(1.0)
            } else {
                1.0
            };
            self.step[i] = if self.free[i] { self.g[i] } else { 0.0 };
        }
        cholesky_solve(&mut self.a, n, &mut self.step)
    }
}

impl Polisher<'_> {
    /// The least joint motion (rad, one per joint) that the linearised body at `q` needs to carry
    /// the attractors' points to their targets: the minimum-norm solution of `J δ = e` over the
    /// joints free to move. What a continuous step along a path requires; a solution that moves
    /// a joint much farther has changed branch.
    pub fn least_motion(&mut self, fields: &Fields, q: &[f64]) -> Result<&[f64]> {
        self.net.check_posture(q)?;
        self.net.eval(&mut self.cur, q)?;
        if !self.normal_equations(fields, q) {
            self.step.iter_mut().for_each(|v| *v = 0.0);
            return Ok(&self.step);
        }
        let n = self.net.dof();
        self.step.copy_from_slice(&self.g);
        self.damped_solve_free(n);
        Ok(&self.step)
    }

    /// Moves `q`, polished within `params`' tolerance, toward `rest` within the null space of the
    /// pulled points: each step is the wish `rest − q` less its part the points would feel,
    /// followed by a polish; a step is kept only when the posture stays within the tolerance and
    /// comes nearer `rest`. The secondary objective of a redundant body; a body without a null
    /// space ends where it started. `q` must already be within the tolerance.
    pub fn rest_in_null_space(
        &mut self,
        fields: &Fields,
        q: &mut [f64],
        rest: &[f64],
        params: &PolishParams,
        null: &NullSpaceParams,
    ) -> Result<PolishSummary> {
        params.validate()?;
        if !(null.max_step_rad.is_finite() && null.max_step_rad > 0.0) {
            return Err(Error::Invalid(format!(
                "null space: max_step_rad = {:e} must be a finite number > 0",
                null.max_step_rad
            )));
        }
        self.net.check_posture(rest)?;
        self.net.check_posture(q)?;
        self.net.eval(&mut self.cur, q)?;
        let (_, mut worst) = cost_of(fields, &self.cur.x);
        let mut summary = PolishSummary {
            worst_mm: worst,
            iterations: 0,
        };
        if worst > params.tolerance_mm {
            return Ok(summary);
        }
        let n = self.net.dof();
        let mut d = distance2(q, rest);
        for _ in 0..null.max_iterations {
            self.net.eval(&mut self.cur, q)?;
            self.normal_equations(fields, q);
            // The wish, on the joints that can move toward the rest posture.
            for (k, l) in self.net.limits.iter().enumerate() {
                let w = rest[k] - q[k];
                let blocked = (q[k] <= l.min && w < 0.0) || (q[k] >= l.max && w > 0.0);
                self.free[k] = self.net.admittance[k] > 0.0 && !blocked;
                self.wish[k] = if self.free[k] { w } else { 0.0 };
            }
            // Its part in the points' row space, (JᵀJ + μI)⁻¹ JᵀJ w, comes off.
            for i in 0..n {
                self.step[i] = if self.free[i] {
                    (0..n)
                        .map(|j| self.jtj[i.min(j) * n + i.max(j)] * self.wish[j])
                        .sum()
                } else {
                    0.0
                };
            }
            self.damped_solve_free(n);
            for i in 0..n {
                self.wish[i] -= self.step[i];
            }
            let largest = self.wish.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if largest < NULL_STOP_RAD {
                break;
            }
            let mut s = (null.max_step_rad / largest).min(1.0);
            let mut kept = false;
            for _ in 0..4 {
                for (k, l) in self.net.limits.iter().enumerate() {
                    self.q_null[k] = (q[k] + s * self.wish[k]).clamp(l.min, l.max);
                }
                let mut trial = std::mem::take(&mut self.q_null);
                let p = self.polish(fields, &mut trial, params);
                self.q_null = trial;
                let p = p?;
                summary.iterations += p.iterations + 1;
                let dt = distance2(&self.q_null, rest);
                if p.worst_mm <= params.tolerance_mm && dt < d {
                    q.copy_from_slice(&self.q_null);
                    (d, worst) = (dt, p.worst_mm);
                    kept = true;
                    break;
                }
                s *= 0.25;
            }
            if !kept {
                break;
            }
        }
        self.net.eval(&mut self.cur, q)?;
        summary.worst_mm = worst;
        Ok(summary)
    }

    /// Solves `(JᵀJ + μI) x = step` over the free joints in place (`step` zero elsewhere), `μ` a
    /// tiny share of JᵀJ's largest diagonal: the minimum-norm solve, regularised only enough to
    /// factor a rank-deficient JᵀJ.
    fn damped_solve_free(&mut self, n: usize) {
        let scale = (0..n)
            .filter(|&i| self.free[i])
            .map(|i| self.jtj[i * n + i])
            .fold(0.0, f64::max)
            .max(1e-300);
        let mu = 1e-9 * scale;
        for i in 0..n {
            for j in 0..n {
                self.a[i * n + j] = if self.free[i] && self.free[j] {
                    self.jtj[i.min(j) * n + i.max(j)]
                } else {
                    0.0
                };
            }
            self.a[i * n + i] += if self.free[i] { mu } else { 1.0 };
            if !self.free[i] {
                self.step[i] = 0.0;
            }
        }
        if !cholesky_solve(&mut self.a, n, &mut self.step) {
            self.step.iter_mut().for_each(|v| *v = 0.0);
        }
    }
}

/// The squared distance between two postures (rad²).
fn distance2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum()
}

/// Half the squared residual over the attractors, and the largest point residual (mm).
fn cost_of(fields: &Fields, x: &[f64]) -> (f64, f64) {
    let mut c = 0.0;
    let mut worst: f64 = 0.0;
    for a in &fields.attractors {
        let p = 3 * a.point;
        let d2: f64 = (0..3).map(|r| (a.target[r] - x[p + r]).powi(2)).sum();
        c += 0.5 * d2;
        worst = worst.max(d2.sqrt());
    }
    (c, worst)
}

/// Solves `a x = b` in place (`a` symmetric positive definite, n × n row-major, overwritten by
/// its Cholesky factor; `b` by `x`); `false` when `a` is not positive definite.
fn cholesky_solve(a: &mut [f64], n: usize, b: &mut [f64]) -> bool {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k * n + i] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    true
}
