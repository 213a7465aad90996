//! The view of two robots sharing a cell (Fig. 11): their motions as run, the motions first
//! imagined where those were re-planned, and the anticipated closest approach.

use nalgebra::{Isometry3, Translation3};

use super::reach::joint_indices;
use super::{RobotId, View};
use crate::error::{Error, Result};
use crate::kinematics::Model;
use crate::tasks::two_robots::{self, Motion, Robot};

/// A robot's base (world ← base, mm) as the view's (m).
fn base_m(r: &Robot) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(r.base.translation.vector * 1e-3),
        r.base.rotation,
    )
}

/// Adds `m`, a motion of the robot drawn as `id` over its joints `joints`, on `layer`: its
/// samples spread evenly over `delay_s .. delay_s + tau_s`, holding the first before.
pub fn add_motion(
    v: &mut View,
    id: RobotId,
    model: &Model,
    joints: &[String],
    m: &Motion,
    layer: &str,
) -> Result<()> {
    let n = m.q.len();
    if n == 0 {
        return Err(Error::Invalid(format!(
            "view: motion on '{layer}' has no samples"
        )));
    }
    let idx = joint_indices(model, joints)?;
    let mut t = vec![0.0];
    let mut q: Vec<f64> = m.q[0].clone();
    for (i, s) in m.q.iter().enumerate() {
        let ti = m.delay_s + m.tau_s * i as f64 / (n - 1).max(1) as f64;
        if ti > t[t.len() - 1] {
            t.push(ti);
            q.extend_from_slice(s);
        }
    }
    v.add_motion(id, layer, &idx, &t, &q)
}

/// Two robots of `model` moving as `run`; `imagined`, where given, are the motions first
/// planned, drawn translucent with their anticipated closest approach (through the schema) and
/// the one of the motions run.
pub fn view(
    title: &str,
    model: &Model,
    robots: [&Robot; 2],
    run: [&Motion; 2],
    imagined: Option<[&Motion; 2]>,
) -> Result<View> {
    let mut v = View::new(title);
    let ids = [
        v.add_robot(model, base_m(robots[0]), &["tcp"])?,
        v.add_robot(model, base_m(robots[1]), &["tcp"])?,
    ];
    // Both robots' `motions` on `layer` and their closest approach (through the schema where
    // `imagined`) as `label`: its distance (mm) and time (s).
    let add_pair = |v: &mut View,
                    motions: [&Motion; 2],
                    layer: &str,
                    imagined: bool,
                    label: &str|
     -> Result<(f64, f64)> {
        for (k, r) in robots.iter().enumerate() {
            add_motion(v, ids[k], model, &r.twin.body.joints, motions[k], layer)?;
        }
        let (d, t, a, b) = two_robots::closest_approach(
            robots[0], motions[0], robots[1], motions[1], imagined, 0.02,
        )?;
        let m3 = |p: [f64; 3]| [p[0] * 1e-3, p[1] * 1e-3, p[2] * 1e-3];
        v.add_approach(label, m3(a), m3(b), d * 1e-3, t)?;
        Ok((d, t))
    };
    for (k, r) in robots.iter().enumerate() {
        v.set_link_radius(ids[k], 1e-3 * r.radii_mm[1])?;
    }
    let (d, t) = add_pair(
        &mut v,
        run,
        "executed",
        false,
        "closest approach as run (true bodies)",
    )?;
    v.note(format!(
        "as run: closest link distance {d:.1} mm at {t:.2} s"
    ));
    if let Some(im) = imagined {
        let (d, t) = add_pair(
            &mut v,
            im,
            "imagined together",
            true,
            "anticipated, together (imagined)",
        )?;
        v.note(format!(
            "imagined together: closest link distance {d:.1} mm at {t:.2} s (translucent)"
        ));
    }
    Ok(v)
}
