//! The segments a robot's links are drawn along, as the page draws them.

use super::*;

/// The segments a robot's links are drawn along at a full posture (world, m): from each joint's
/// parent (or the base) to the joint, and from a joint to each frame that ends a link, except
/// where the links are [drawn by their visuals](RobotView::drawn_by_visuals). The page draws a
/// capsule along each in three.js; tests compare its pixels with these.
pub fn link_segments(robot: &RobotView, posture: &[f64]) -> Vec<([f64; 3], [f64; 3])> {
    segments(robot, posture, true)
}

/// The links' segments; `drawn`: only those drawn as capsules.
pub(super) fn segments(
    robot: &RobotView,
    posture: &[f64],
    drawn: bool,
) -> Vec<([f64; 3], [f64; 3])> {
    let capsule = |carrier: Option<usize>| !drawn || !robot.drawn_by_visuals.contains(&carrier);
    let iso = |p: &Pose| {
        Isometry3::from_parts(
            nalgebra::Translation3::new(p[0], p[1], p[2]),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                p[6], p[3], p[4], p[5],
            )),
        )
    };
    let base = iso(&robot.base);
    let mut poses: Vec<Isometry3<f64>> = Vec::with_capacity(robot.joints.len());
    let mut out = Vec::new();
    let mut push = |a: Point3<f64>, b: Point3<f64>| {
        if (b - a).norm() > LINK_MIN_M {
            out.push((to3(a), to3(b)));
        }
    };
    for (i, j) in robot.joints.iter().enumerate() {
        let axis = nalgebra::Unit::new_normalize(nalgebra::Vector3::from(j.axis));
        let q = posture[i];
        let motion = match j.kind {
            JointKind::Prismatic => Isometry3::from_parts(
                nalgebra::Translation3::from(axis.into_inner() * q),
                nalgebra::UnitQuaternion::identity(),
            ),
            _ => Isometry3::from_parts(
                nalgebra::Translation3::identity(),
                nalgebra::UnitQuaternion::from_axis_angle(&axis, q),
            ),
        };
        let parent = j.parent.map_or(base, |p| poses[p]);
        let at_rest = parent * iso(&j.origin);
        if capsule(j.parent) {
            push(parent * Point3::origin(), at_rest * Point3::origin());
        }
        poses.push(at_rest * motion);
    }
    for f in robot.frames.iter().filter(|f| capsule(f.parent)) {
        let parent = f.parent.map_or(base, |p| poses[p]);
        push(
            parent * Point3::origin(),
            parent * iso(&f.offset) * Point3::origin(),
        );
    }
    out
}

/// About `most` of `0..n`, evenly spread, always with the last.
pub(super) fn thin_indices(n: usize, most: usize) -> impl Iterator<Item = usize> {
    let stride = (n / most.max(1)).max(1);
    (0..n)
        .step_by(stride)
        .chain((n > 0 && !(n - 1).is_multiple_of(stride)).then(|| n - 1))
}

/// Links shorter than this are not drawn (m).
pub const LINK_MIN_M: f64 = 1e-4;

pub(super) fn to3(p: Point3<f64>) -> [f64; 3] {
    [p.x, p.y, p.z]
}
