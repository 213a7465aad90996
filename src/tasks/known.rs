//! Where a body schema may be trusted: the box its training data filled (from the schema's
//! metadata, mm), widened by a margin. Outside it the network extrapolates, so imagination does
//! not take its "reached" there. `None`: no box (the exact kinematics), trusted everywhere.

use crate::kinematics::TwoArms;
use crate::pmp::preset::Knowledge;
pub use crate::schema::eval::{Box6, MARGIN_MM, within};

/// The learnt volumes of the right and left hands of `arms`: the schema's own box for the arm
/// it was learnt on, mirrored (y → −y) for the other ([`crate::schema::eval::arm_boxes_mm`]).
pub fn arm_boxes(knowledge: &Knowledge, arms: &TwoArms) -> (Option<Box6>, Option<Box6>) {
    match knowledge {
        Knowledge::Schema(s) => crate::schema::eval::arm_boxes_mm(s, arms),
        Knowledge::Exact => (None, None),
    }
}
