//! Solid shapes of a scene (mm, the world frame) and the distances the planners need: point to
//! shape (signed), segment to shape (a certified lower bound), segment to segment (capsules).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The largest coordinate or length a scene may hold (mm): a workcell spans metres, and numbers
/// far beyond overflow into infinities in the geometry.
pub const MAX_MM: f64 = 100_000.0;

/// Whether `v` is a coordinate a scene can hold: finite and within ±[`MAX_MM`].
pub fn in_scene(v: f64) -> bool {
    v.is_finite() && v.abs() <= MAX_MM
}

pub use crate::kinematics::clearance::{
    P3, dist, lerp, norm, segment_segment_closest, segment_segment_distance,
};
use crate::kinematics::clearance::{dot, sub};

/// A solid: axis-aligned box, sphere, or upright cylinder (axis along z).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "snake_case", deny_unknown_fields)]
pub enum Shape {
    /// An axis-aligned box.
    Box {
        /// Centre (mm).
        center_mm: P3,
        /// Edge lengths along x, y, z (mm).
        size_mm: P3,
    },
    /// A sphere.
    Sphere {
        /// Centre (mm).
        center_mm: P3,
        /// Radius (mm).
        radius_mm: f64,
    },
    /// An upright cylinder, its axis along z.
    Cylinder {
        /// Centre of the bottom face (mm).
        base_mm: P3,
        /// Radius (mm).
        radius_mm: f64,
        /// Height along z (mm).
        height_mm: f64,
    },
}

impl Shape {
    /// Refuses coordinates beyond ±[`MAX_MM`] and sizes that are not positive; `what` names the
    /// shape in the error.
    pub fn validate(&self, what: &str) -> Result<()> {
        let finite = |v: &[f64]| v.iter().all(|x| in_scene(*x));
        let length = |v: f64| in_scene(v) && v > 0.0;
        let ok = match self {
            Shape::Box { center_mm, size_mm } => {
                finite(center_mm) && size_mm.iter().all(|s| length(*s))
            }
            Shape::Sphere {
                center_mm,
                radius_mm,
            } => finite(center_mm) && length(*radius_mm),
            Shape::Cylinder {
                base_mm,
                radius_mm,
                height_mm,
            } => finite(base_mm) && length(*radius_mm) && length(*height_mm),
        };
        if ok {
            Ok(())
        } else {
            Err(Error::Invalid(format!(
                "{what}: {self:?} needs coordinates within ±{MAX_MM} mm and positive sizes"
            )))
        }
    }

    /// Signed distance from `p` to the surface (mm): negative inside.
    pub fn distance(&self, p: P3) -> f64 {
        match self {
            Shape::Box { center_mm, size_mm } => {
                let q: P3 = [0, 1, 2].map(|k| (p[k] - center_mm[k]).abs() - 0.5 * size_mm[k]);
                let outside = norm(q.map(|v| v.max(0.0)));
                let inside = q[0].max(q[1]).max(q[2]).min(0.0);
                outside + inside
            }
            Shape::Sphere {
                center_mm,
                radius_mm,
            } => dist(p, *center_mm) - radius_mm,
            Shape::Cylinder {
                base_mm,
                radius_mm,
                height_mm,
            } => {
                let r = ((p[0] - base_mm[0]).powi(2) + (p[1] - base_mm[1]).powi(2)).sqrt();
                let dr = r - radius_mm;
                let dz = (p[2] - base_mm[2] - 0.5 * height_mm).abs() - 0.5 * height_mm;
                let outside = (dr.max(0.0).powi(2) + dz.max(0.0).powi(2)).sqrt();
                outside + dr.max(dz).min(0.0)
            }
        }
    }

    /// Highest point of the shape (mm).
    pub fn top(&self) -> f64 {
        match self {
            Shape::Box { center_mm, size_mm } => center_mm[2] + 0.5 * size_mm[2],
            Shape::Sphere {
                center_mm,
                radius_mm,
            } => center_mm[2] + radius_mm,
            Shape::Cylinder {
                base_mm, height_mm, ..
            } => base_mm[2] + height_mm,
        }
    }

    /// A point of the shape's footprint centre (mm), for placing a bump's peak.
    pub fn center(&self) -> P3 {
        match self {
            Shape::Box { center_mm, .. } | Shape::Sphere { center_mm, .. } => *center_mm,
            Shape::Cylinder {
                base_mm, height_mm, ..
            } => [base_mm[0], base_mm[1], base_mm[2] + 0.5 * height_mm],
        }
    }

    /// A lower bound on the distance from the segment a–b to the shape: the signed distance is
    /// 1-Lipschitz, so sampling every `step` mm loses at most step/2.
    pub fn segment_distance(&self, a: P3, b: P3, step: f64) -> f64 {
        if let Shape::Sphere {
            center_mm,
            radius_mm,
        } = self
        {
            return point_segment_distance(*center_mm, a, b) - radius_mm;
        }
        let len = dist(a, b);
        let n = ((len / step).ceil() as usize).max(1);
        let mut best = f64::INFINITY;
        for i in 0..=n {
            best = best.min(self.distance(lerp(a, b, i as f64 / n as f64)));
        }
        best - 0.5 * len / n as f64
    }
}

/// Distance from `p` to the segment a–b.
pub fn point_segment_distance(p: P3, a: P3, b: P3) -> f64 {
    let ab = sub(b, a);
    let l2 = dot(ab, ab);
    let s = if l2 > 0.0 {
        (dot(sub(p, a), ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist(p, lerp(a, b, s))
}
