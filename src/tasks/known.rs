//! Where a body schema may be trusted: the box its training data filled (from the schema's
//! metadata, mm), widened by a margin. Outside it the network extrapolates, so imagination does
//! not take its "reached" there. `None`: no box (the exact kinematics), trusted everywhere.

use crate::pmp::preset::Knowledge;
pub use crate::schema::eval::{Box6, MARGIN_MM, within};

/// The learnt volumes of the iCub's right and left palm: the schema's own box for the arm it
/// was learnt on, mirrored (y → −y) for the other
/// ([`crate::schema::eval::icub_arm_boxes_mm`]).
pub fn icub_arms(knowledge: &Knowledge) -> (Option<Box6>, Option<Box6>) {
    match knowledge {
        Knowledge::Schema(s) => crate::schema::eval::icub_arm_boxes_mm(s),
        Knowledge::Exact => (None, None),
    }
}
