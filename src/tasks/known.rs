//! Where a body schema may be trusted: the box its training data filled (from the schema's
//! metadata, mm), widened by a margin. Outside it the network extrapolates, so imagination does
//! not take its "reached" there. `None`: no box (the exact kinematics), trusted everywhere.

use super::geometry::P3;
use crate::pmp::preset::Knowledge;

/// How far outside the training box a point may lie and still be trusted (mm).
pub const MARGIN_MM: f64 = 10.0;

/// A box [x_min, x_max, y_min, y_max, z_min, z_max] (mm).
pub type Box6 = [f64; 6];

/// `x` lies inside `b` widened by [`MARGIN_MM`] (always, without a box).
pub fn within(b: &Option<Box6>, x: P3) -> bool {
    b.is_none_or(|b| {
        (0..3).all(|k| x[k] >= b[2 * k] - MARGIN_MM && x[k] <= b[2 * k + 1] + MARGIN_MM)
    })
}

/// The learnt volumes of the iCub's right and left palm: the schema's own box for the arm it
/// was learnt on, mirrored (y → −y) for the other.
pub fn icub_arms(knowledge: &Knowledge) -> (Option<Box6>, Option<Box6>) {
    match knowledge {
        Knowledge::Schema(s) => {
            let b = crate::schema::eval::training_box_mm(s);
            let own_right = s.meta.joints.iter().any(|j| j.starts_with("r_"));
            let mirror = b.map(|b| [b[0], b[1], -b[3], -b[2], b[4], b[5]]);
            if own_right { (b, mirror) } else { (mirror, b) }
        }
        Knowledge::Exact => (None, None),
    }
}
