//! Time base generators (SPEC §3): the gain Γ(t) = ξ̇ / (1 − ξ) that makes the relaxation reach
//! equilibrium at a chosen time instead of asymptotically.
//!
//! The relaxation only ever needs the integral of Γ over a step,
//! `Δu = ∫ Γ dt = ln((1 − ξ(t0)) / (1 − ξ(t1)))`, which is finite for every step except one that
//! ends at the terminal time, where it is infinite: the integrator handles that step (see
//! [`super::relax`]).

use crate::error::{Error, Result};

/// The longest motion a time base takes (s).
pub const MAX_TAU_S: f64 = 600.0;

/// How the relaxation is timed.
#[derive(Debug, Clone, PartialEq)]
pub enum TimeBase {
    /// Minimum-jerk ξ(s) = 6s⁵ − 15s⁴ + 10s³, s = t/τ: equilibrium at t = τ, bell-shaped speed.
    MinimumJerk {
        /// Duration τ of the motion (s).
        tau: f64,
    },
    /// The neural TBG of the paper's appendix: two reciprocally inhibiting neurons ξ₁ (go) and
    /// ξ₂ = 1 − ξ₁ (stop), ξ̇₁ = −ξ̇₂ = γ (ξ₁ ξ₂)^β, β ∈ (0, 1), started at ξ₁ = `xi0`. The stop
    /// neuron is a terminal attractor (ξ̇₂ ≈ −γ ξ₂^β near the end), so ξ reaches 1 in finite
    /// time; the table of ξ(t) is integrated once, at construction.
    Neural(NeuralTbg),
    /// No time base (Γ = `gain`, constant): the plain asymptotic relaxation, run for `duration`.
    Asymptotic {
        /// The constant gain Γ (1/s).
        gain: f64,
        /// How long the relaxation runs (s).
        duration: f64,
    },
}

/// The two-neuron TBG with its integrated ξ(t) table.
#[derive(Debug, Clone, PartialEq)]
pub struct NeuralTbg {
    /// Exponent β of the neurons' coupling, in (0, 1).
    pub beta: f64,
    /// Rate γ (1/s).
    pub gamma: f64,
    /// The go neuron's start ξ₁(0), in (0, 0.5).
    pub xi0: f64,
    dt: f64,
    /// The stop neuron ξ₂ = 1 − ξ at t = k·dt, ending with the first sample where it is 0.
    table: Vec<f64>,
}

impl NeuralTbg {
    /// Integrates ξ(t) on a fine grid (RK4; the stop neuron is clamped at 0, where its terminal
    /// attractor ends the motion exactly).
    pub fn new(beta: f64, gamma: f64, xi0: f64) -> Result<NeuralTbg> {
        if !(beta > 0.0 && beta < 1.0) {
            return Err(Error::Invalid(format!(
                "neural TBG: beta = {} must lie in (0, 1) (beta > 2/3 keeps the jerk bounded)",
                crate::io::shown(beta)
            )));
        }
        if !(gamma.is_finite() && gamma > 0.0) {
            return Err(Error::Invalid(format!(
                "neural TBG: gamma = {} must be a positive number (1/s)",
                crate::io::shown(gamma)
            )));
        }
        if !(xi0 > 0.0 && xi0 < 0.5) {
            return Err(Error::Invalid(format!(
                "neural TBG: xi0 = {} must lie in (0, 0.5): ξ = 0 is a fixed point, the go \
                 neuron needs a seed",
                crate::io::shown(xi0)
            )));
        }
        let total = Self::predicted_duration(beta, gamma, xi0);
        if !(total.is_finite() && total > 0.0 && total <= MAX_TAU_S) {
            return Err(Error::Invalid(format!(
                "neural TBG: beta = {beta}, gamma = {}, xi0 = {xi0} give a motion of {total:e} s, \
                 not a duration in (0, {MAX_TAU_S}] s (raise gamma)",
                crate::io::shown(gamma)
            )));
        }
        let dt = total / 20_000.0;
        // Both neurons are integrated, so the stop neuron keeps full precision near 0 (ξ itself
        // cannot resolve 1 − ξ below 1e-16, where a terminal attractor still has time to run).
        let rate = |go: f64, stop: f64| gamma * (go.max(0.0) * stop.max(0.0)).powf(beta);
        let mut table = vec![1.0 - xi0];
        let (mut go, mut stop) = (xi0, 1.0 - xi0);
        while table.len() < 400_000 {
            let k1 = rate(go, stop);
            if stop - dt * k1 <= 0.0 {
                // The stop neuron reaches 0 within this step: finite-time arrival.
                table.push(0.0);
                break;
            }
            let k2 = rate(go + 0.5 * dt * k1, stop - 0.5 * dt * k1);
            let k3 = rate(go + 0.5 * dt * k2, stop - 0.5 * dt * k2);
            let k4 = rate(go + dt * k3, stop - dt * k3);
            let d = dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            go += d;
            stop -= d;
            if stop <= 0.0 {
                table.push(0.0);
                break;
            }
            table.push(stop);
        }
        Ok(NeuralTbg {
            beta,
            gamma,
            xi0,
            dt,
            table,
        })
    }

    /// Time for ξ to go from `xi0` to 1: (1/γ) ∫ (ξ(1 − ξ))^−β dξ, by the midpoint rule in a
    /// variable that removes the endpoint singularities.
    pub fn predicted_duration(beta: f64, gamma: f64, xi0: f64) -> f64 {
        // ξ = w^(1/(1−β)) near 0 and symmetric near 1: split at 1/2, substitute y = s^(1/(1−β)).
        let p = 1.0 / (1.0 - beta);
        let half = |lo: f64| {
            // ∫_lo^{1/2} (y(1−y))^−β dy with y = s^p, dy = p s^(p−1) ds, y^−β = s^(−βp).
            let (s0, s1) = (lo.powf(1.0 / p), 0.5f64.powf(1.0 / p));
            let n = 20_000;
            let h = (s1 - s0) / n as f64;
            (0..n)
                .map(|i| {
                    let s = s0 + (i as f64 + 0.5) * h;
                    let y = s.powf(p);
                    p * s.powf(p - 1.0 - beta * p) * (1.0 - y).powf(-beta) * h
                })
                .sum::<f64>()
        };
        (half(xi0) + half(0.0)) / gamma
    }

    /// Arrival time of the stop neuron alone, ẏ = −γ y^β from y = 1, integrated like the table
    /// (RK4, step `dt`, until y reaches 0). Its closed form is 1 / (γ (1 − β)).
    pub fn stop_neuron_arrival(beta: f64, gamma: f64, dt: f64) -> f64 {
        let rate = |y: f64| -gamma * y.max(0.0).powf(beta);
        let (mut y, mut t) = (1.0f64, 0.0);
        while y > 0.0 && t < 1e6 {
            let k1 = rate(y);
            let k2 = rate(y + 0.5 * dt * k1);
            let k3 = rate(y + 0.5 * dt * k2);
            let k4 = rate(y + dt * k3);
            let next = y + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            if next <= 0.0 {
                // Arrival inside this step: the last stretch at the current rate.
                return t + (y / -k1).min(dt);
            }
            y = next;
            t += dt;
        }
        t
    }

    /// Terminal time: the first table time where ξ = 1.
    pub fn duration(&self) -> f64 {
        (self.table.len() - 1) as f64 * self.dt
    }

    /// The stop neuron's activity 1 − ξ(t) (linear between table samples).
    fn stop(&self, t: f64) -> f64 {
        if t <= 0.0 {
            return 1.0 - self.xi0;
        }
        let f = t / self.dt;
        let k = f.floor() as usize;
        if k + 1 >= self.table.len() {
            return 0.0;
        }
        let w = f - k as f64;
        self.table[k] * (1.0 - w) + self.table[k + 1] * w
    }

    fn xi(&self, t: f64) -> f64 {
        1.0 - self.stop(t)
    }
}

impl TimeBase {
    /// A minimum-jerk time base of duration `tau` (s), refused unless 0 < τ ≤ [`MAX_TAU_S`].
    pub fn minimum_jerk(tau: f64) -> Result<TimeBase> {
        if !(tau.is_finite() && tau > 0.0 && tau <= MAX_TAU_S) {
            return Err(Error::Invalid(format!(
                "time base: tau = {tau:e} s must be a duration in (0, {MAX_TAU_S}] s"
            )));
        }
        Ok(TimeBase::MinimumJerk { tau })
    }

    /// Time at which the motion ends (equilibrium for the terminal-attractor time bases).
    pub fn duration(&self) -> f64 {
        match self {
            TimeBase::MinimumJerk { tau } => *tau,
            TimeBase::Neural(n) => n.duration(),
            TimeBase::Asymptotic { duration, .. } => *duration,
        }
    }

    /// Whether Γ diverges at the end (equilibrium is reached at [`TimeBase::duration`]).
    pub fn is_terminal(&self) -> bool {
        !matches!(self, TimeBase::Asymptotic { .. })
    }

    /// The time base's progress ξ(t) ∈ [0, 1] (for the asymptotic case, 1 − e^(−gain·t)).
    pub fn xi(&self, t: f64) -> f64 {
        match self {
            TimeBase::MinimumJerk { tau } => {
                let s = (t / tau).clamp(0.0, 1.0);
                s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
            }
            TimeBase::Neural(n) => n.xi(t),
            TimeBase::Asymptotic { gain, .. } => 1.0 - (-gain * t.max(0.0)).exp(),
        }
    }

    /// Γ(t) = ξ̇ / (1 − ξ) (infinite at the terminal time).
    pub fn gamma(&self, t: f64) -> f64 {
        match self {
            TimeBase::MinimumJerk { tau } => {
                let s = (t / tau).clamp(0.0, 1.0);
                let xi = self.xi(t);
                let xidot = 30.0 * s * s * (1.0 - s) * (1.0 - s) / tau;
                if xi >= 1.0 {
                    f64::INFINITY
                } else {
                    xidot / (1.0 - xi)
                }
            }
            TimeBase::Neural(n) => {
                let y = n.stop(t);
                if y <= 0.0 {
                    f64::INFINITY
                } else {
                    n.gamma * (1.0 - y).powf(n.beta) * y.powf(n.beta - 1.0)
                }
            }
            TimeBase::Asymptotic { gain, .. } => *gain,
        }
    }

    /// ∫ Γ dt over [t0, t1]; `f64::INFINITY` when the step reaches the terminal time.
    pub fn gain_integral(&self, t0: f64, t1: f64) -> f64 {
        match self {
            TimeBase::Asymptotic { gain, .. } => gain * (t1 - t0).max(0.0),
            _ => {
                let (a, b) = match self {
                    TimeBase::Neural(n) => (n.stop(t0), n.stop(t1)),
                    _ => (1.0 - self.xi(t0), 1.0 - self.xi(t1)),
                };
                if b <= 0.0 {
                    f64::INFINITY
                } else {
                    (a / b).ln().max(0.0)
                }
            }
        }
    }
}
