//! Virtual trajectories (SPEC §6): the path an attractor's virtual target follows from the
//! effector's start to its goal, as the time base's progress ξ goes from 0 to 1. The effector
//! tracks the moving point through the relaxation; at ξ = 1 the target is the goal itself.
//!
//! A path is a sequence of legs, each ending at a waypoint (the last at the goal) and each
//! straight or raised by a bump: straight, a bump over obstacles, and their composition.

use crate::error::{Error, Result};

/// One leg of a path: to a waypoint (or the goal), straight or bumped.
#[derive(Debug, Clone, PartialEq)]
pub struct Leg {
    /// Where the leg ends (mm); `None`: at the attractor's goal.
    pub to: Option<[f64; 3]>,
    /// Height of the bump (mm); 0: straight.
    pub bump_mm: f64,
    /// Unit direction the bump raises the path in (e.g. up, [0, 0, 1]).
    pub up: [f64; 3],
    /// Where along the leg the bump peaks, in (0, 1).
    pub peak: f64,
}

impl Leg {
    /// A straight leg to `to` (`None`: the goal).
    pub fn straight(to: Option<[f64; 3]>) -> Leg {
        Leg {
            to,
            bump_mm: 0.0,
            up: [0.0, 0.0, 1.0],
            peak: 0.5,
        }
    }

    /// The bump's profile at s ∈ [0, 1]: 0 at both ends, 1 at the peak, smooth (C¹), with zero
    /// slope at the ends and the peak.
    pub fn profile(&self, s: f64) -> f64 {
        let s = s.clamp(0.0, 1.0);
        let p = self.peak;
        let u = if s <= p {
            0.5 * s / p
        } else {
            0.5 + 0.5 * (s - p) / (1.0 - p)
        };
        let v = (std::f64::consts::PI * u).sin();
        v * v
    }
}

/// A virtual trajectory from the effector's start to its goal.
#[derive(Debug, Clone, PartialEq)]
pub struct VirtualPath {
    /// The legs in order, the last ending at the goal.
    pub legs: Vec<Leg>,
}

impl VirtualPath {
    /// The straight path (the relaxation's default).
    pub fn straight() -> VirtualPath {
        VirtualPath {
            legs: vec![Leg::straight(None)],
        }
    }

    /// One bump of `height_mm` in direction `up`, peaking at `peak` of the way.
    pub fn bump(height_mm: f64, up: [f64; 3], peak: f64) -> Result<VirtualPath> {
        let p = VirtualPath {
            legs: vec![Leg {
                to: None,
                bump_mm: height_mm,
                up,
                peak,
            }],
        };
        p.validate()?;
        Ok(p)
    }

    /// Refuses an empty path, a goal-ending leg that is not the last (or a last that is not), a
    /// non-finite waypoint, a negative bump, a bump direction that is not a unit vector and a peak
    /// outside (0, 1).
    pub fn validate(&self) -> Result<()> {
        if self.legs.is_empty() {
            return Err(Error::Invalid(
                "a virtual path needs at least one leg".into(),
            ));
        }
        for (i, l) in self.legs.iter().enumerate() {
            let last = i + 1 == self.legs.len();
            if last != l.to.is_none() {
                return Err(Error::Invalid(format!(
                    "virtual path leg {i}: only the last leg ends at the goal (to = none)"
                )));
            }
            if let Some(t) = l.to
                && t.iter().any(|v| !v.is_finite())
            {
                return Err(Error::Invalid(format!(
                    "virtual path leg {i}: waypoint {t:?} is not finite"
                )));
            }
            let n = l.up.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !(l.bump_mm.is_finite() && l.bump_mm >= 0.0) {
                return Err(Error::Invalid(format!(
                    "virtual path leg {i}: bump height {} mm must be finite and ≥ 0",
                    l.bump_mm
                )));
            }
            if l.bump_mm > 0.0 && ((n - 1.0).abs() >= 1e-6 || n.is_nan()) {
                return Err(Error::Invalid(format!(
                    "virtual path leg {i}: bump direction {:?} must be a unit vector",
                    l.up
                )));
            }
            if !(l.peak > 0.0 && l.peak < 1.0) {
                return Err(Error::Invalid(format!(
                    "virtual path leg {i}: peak {} must be in (0, 1)",
                    l.peak
                )));
            }
        }
        Ok(())
    }

    /// The point at progress ξ ∈ [0, 1] from `start` to `goal` (mm). The legs share ξ in
    /// proportion to their chord lengths. Allocates nothing.
    pub fn point(&self, start: [f64; 3], goal: [f64; 3], xi: f64) -> [f64; 3] {
        let xi = xi.clamp(0.0, 1.0);
        let end = |l: &Leg| l.to.unwrap_or(goal);
        let dist = |a: [f64; 3], b: [f64; 3]| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        let mut total = 0.0;
        let mut from = start;
        for l in &self.legs {
            total += dist(from, end(l));
            from = end(l);
        }
        let mut from = start;
        let mut done = 0.0;
        let n = self.legs.len();
        for (i, l) in self.legs.iter().enumerate() {
            let to = end(l);
            let len = dist(from, to);
            let share = if total > 0.0 {
                len / total
            } else {
                1.0 / n as f64
            };
            if xi <= done + share || i + 1 == n {
                let s = if share > 0.0 {
                    ((xi - done) / share).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                let b = l.bump_mm * l.profile(s);
                return [
                    from[0] + s * (to[0] - from[0]) + b * l.up[0],
                    from[1] + s * (to[1] - from[1]) + b * l.up[1],
                    from[2] + s * (to[2] - from[2]) + b * l.up[2],
                ];
            }
            done += share;
            from = to;
        }
        goal
    }
}
