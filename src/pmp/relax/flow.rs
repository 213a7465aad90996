//! One step of the field flow: the task-space admittance B A Bᵀ over the free joints, its
//! eigen-decomposition and the integrated flow, the joints that meet a stop re-solved for, the
//! joint field added. The reach loop runs it every step: it writes only into the buffers
//! [`Relaxation`] holds, and allocates nothing.

use nalgebra::{DMatrix, DVector, SMatrix, SymmetricEigen};

use super::{Integrator, RelaxParams, Relaxation};
use crate::pmp::field::Fields;

impl Relaxation<'_> {
    /// One step of the field flow over a time-base increment `du`, into `self.dq`.
    pub(super) fn field_step(&mut self, du: f64, params: &RelaxParams, fields: &Fields) {
        let n = self.net.dof();
        self.stopped.iter_mut().for_each(|s| *s = false);
        self.dq.iter_mut().for_each(|d| *d = 0.0);
        self.aeff.copy_from_slice(&self.net.admittance);
        let mut reweighted = params.limit_band <= 0.0;
        // Each round re-solves for the joints not yet at a stop.
        for _round in 0..=n + 1 {
            self.form_task_admittance();
            if !self.flow_weights(du, params) {
                break;
            }
            let largest = self.free_joint_steps();
            if !reweighted {
                reweighted = true;
                if self.yield_near_limits(params) {
                    self.dq.iter_mut().for_each(|d| *d = 0.0);
                    continue;
                }
            }
            let shrink = if largest > params.max_joint_step {
                params.max_joint_step / largest
            } else {
                1.0
            };
            if !self.stop_at_limits(shrink) {
                break;
            }
            // Re-solve for the remaining joints: reset their steps.
            for c in 0..n {
                if !self.stopped[c] {
                    self.dq[c] = 0.0;
                }
            }
        }
        // The joint field, explicit and bounded (off in the terminal phase, where du = ∞).
        if du.is_finite() && self.a_max > 0.0 {
            self.add_joint_field(du, fields);
        }
    }

    /// S = B A Bᵀ over the free joints (A: the effective admittance).
    fn form_task_admittance(&mut self) {
        let m = self.e.len();
        self.s.fill(0.0);
        for c in 0..self.net.dof() {
            let a = self.aeff[c];
            if a == 0.0 || self.stopped[c] {
                continue;
            }
            for i in 0..m {
                let bi = self.b[(i, c)] * a;
                for j in 0..=i {
                    self.s[(i, j)] += bi * self.b[(j, c)];
                }
            }
        }
        for i in 0..m {
            for j in 0..i {
                self.s[(j, i)] = self.s[(i, j)];
            }
        }
    }

    /// The task-space flow w = V φ(sΛ, h) Vᵀ e · s over the step, from S's eigen-decomposition
    /// (φ: the exponential integrator's or Euler's); `false` when S is zero (nothing moves).
    fn flow_weights(&mut self, du: f64, params: &RelaxParams) -> bool {
        sym_eigen(&self.s, &mut self.vals, &mut self.vecs);
        let lmax = self.vals.iter().cloned().fold(0.0, f64::max);
        if lmax <= 1e-300 {
            return false;
        }
        let scale = if params.shaping { 1.0 / lmax } else { 1.0 };
        let h = match params.integrator {
            Integrator::Exponential => du.min(params.equilibrium_gain),
            Integrator::Euler => du.min(1.0),
        };
        // c = Vᵀ e', then w = V φ(sΛ, h) c · s.
        self.c.gemv_tr(1.0, &self.vecs, &self.e, 0.0);
        for (k, ck) in self.c.iter_mut().enumerate() {
            let mu = scale * self.vals[k].max(0.0);
            let phi = match params.integrator {
                Integrator::Exponential => {
                    if mu * h < 1e-8 {
                        h
                    } else {
                        -(-mu * h).exp_m1() / mu
                    }
                }
                Integrator::Euler => h,
            };
            *ck *= phi * scale;
        }
        self.w.gemv(1.0, &self.vecs, &self.c, 0.0);
        true
    }

    /// Δq = A Bᵀ w for the free joints; returns the largest, which the trust region bounds.
    fn free_joint_steps(&mut self) -> f64 {
        let m = self.e.len();
        let mut largest: f64 = 0.0;
        for c in 0..self.net.dof() {
            if self.aeff[c] == 0.0 || self.stopped[c] {
                continue;
            }
            let mut t = 0.0;
            for i in 0..m {
                t += self.b[(i, c)] * self.w[i];
            }
            let d = self.aeff[c] * t;
            self.dq[c] = d;
            largest = largest.max(d.abs());
        }
        largest
    }

    /// Admittance shaping near the limits: a joint heading into a limit within the band yields
    /// in proportion to its distance, so the others take the motion. Whether any yielded.
    fn yield_near_limits(&mut self, params: &RelaxParams) -> bool {
        let limits = &self.net.limits;
        let mut changed = false;
        for c in 0..self.net.dof() {
            let l = limits[c];
            let band = params.limit_band * l.span();
            let d = if self.dq[c] > 0.0 {
                l.max - self.q[c]
            } else {
                self.q[c] - l.min
            };
            if self.aeff[c] > 0.0 && d < band {
                self.aeff[c] *= (d / band).max(0.02);
                changed = true;
            }
        }
        changed
    }

    /// Scales the free joints' steps by `shrink` and stops each that would pass a limit at it;
    /// whether any stopped.
    fn stop_at_limits(&mut self, shrink: f64) -> bool {
        let m = self.e.len();
        let limits = &self.net.limits;
        let mut any_stop = false;
        for c in 0..self.net.dof() {
            if self.aeff[c] == 0.0 || self.stopped[c] {
                continue;
            }
            self.dq[c] *= shrink;
            let target = self.q[c] + self.dq[c];
            let l = limits[c];
            let stop = if target > l.max {
                Some(l.max)
            } else if target < l.min {
                Some(l.min)
            } else {
                None
            };
            if let Some(at) = stop {
                // The joint meets its stop; its motion there is taken off the error the
                // other joints must still cover.
                let d = at - self.q[c];
                self.dq[c] = d;
                self.stopped[c] = true;
                for i in 0..m {
                    self.e[i] -= self.b[(i, c)] * d;
                }
                any_stop = true;
            }
        }
        any_stop
    }

    /// The joint field on the free joints: a push back from the limit margins and toward the
    /// rest posture, explicit and bounded, each joint kept in its limits.
    fn add_joint_field(&mut self, du: f64, fields: &Fields) {
        let limits = &self.net.limits;
        let f = du.min(1.0);
        let jf = &fields.joint;
        for c in 0..self.net.dof() {
            let a = self.aeff[c];
            if a == 0.0 || self.stopped[c] {
                continue;
            }
            let w = f * a / self.a_max;
            let l = limits[c];
            let q = self.q[c] + self.dq[c];
            let band = jf.limit_margin * l.span();
            let mut push = 0.0;
            if band > 0.0 {
                if q - l.min < band {
                    push += jf.limit_gain * (band - (q - l.min));
                }
                if l.max - q < band {
                    push -= jf.limit_gain * (band - (l.max - q));
                }
            }
            if let Some(rest) = &jf.rest {
                push += rest.gain * (rest.posture[c] - q);
            }
            self.dq[c] = (q + w * push).clamp(l.min, l.max) - self.q[c];
        }
    }
}

/// Symmetric eigen-decomposition into preallocated buffers; sizes 3, 6 and 9 (one, two and three
/// goals) stay on the stack.
fn sym_eigen(s: &DMatrix<f64>, vals: &mut DVector<f64>, vecs: &mut DMatrix<f64>) {
    macro_rules! fixed {
        ($n:literal) => {{
            let m = SMatrix::<f64, $n, $n>::from_fn(|r, c| s[(r, c)]);
            let e = SymmetricEigen::new(m);
            for i in 0..$n {
                vals[i] = e.eigenvalues[i];
                for r in 0..$n {
                    vecs[(r, i)] = e.eigenvectors[(r, i)];
                }
            }
        }};
    }
    match s.nrows() {
        0 => {}
        3 => fixed!(3),
        6 => fixed!(6),
        9 => fixed!(9),
        _ => {
            let e = SymmetricEigen::new(s.clone());
            vals.copy_from(&e.eigenvalues);
            vecs.copy_from(&e.eigenvectors);
        }
    }
}
