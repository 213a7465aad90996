//! The view of one reach: the robot moving, the true hand path, the one its model predicted, and
//! the goals.

use nalgebra::{Isometry3, Point3};

use super::View;
use crate::error::{Error, Result};
use crate::io::trajectory::TrajectoryFile;
use crate::kinematics::Model;

/// Colour of a hand's true path.
pub const TRUE_COLOUR: &str = "#3ddc84";
/// Colour of the path the body's model predicted.
pub const PREDICTED_COLOUR: &str = "#ffb347";

/// Model indices of `joints`, refused with the name of one the model lacks.
pub fn joint_indices(model: &Model, joints: &[String]) -> Result<Vec<usize>> {
    joints.iter().map(|j| model.joint_index(j)).collect()
}

/// Where the description puts `frame` at each posture of `q` (`joints.len()` values each, for
/// the model joints `joints`; the others at home), in the world of `base` (m).
pub fn true_path(
    model: &Model,
    base: &Isometry3<f64>,
    joints: &[usize],
    frame: usize,
    q: &[f64],
) -> Vec<[f64; 3]> {
    let mut posture = model.home();
    let mut poses = vec![Isometry3::identity(); model.joints.len()];
    q.chunks_exact(joints.len().max(1))
        .map(|s| {
            for (k, &j) in joints.iter().enumerate() {
                posture[j] = s[k];
            }
            model.forward_joints(&posture, &mut poses);
            let p = base * (model.frame_pose(frame, &poses) * Point3::origin());
            [p.x, p.y, p.z]
        })
        .collect()
}

/// The view of a recorded reach of `model`.
pub fn view(model: &Model, file: &TrajectoryFile, title: &str) -> Result<View> {
    file.validate()?;
    let joints = joint_indices(model, &file.joints).map_err(|e| {
        Error::Invalid(format!(
            "the trajectory's joints and robot '{}': {e}",
            model.name
        ))
    })?;
    let mut v = View::new(title);
    let drawn: Vec<&str> = file
        .points
        .iter()
        .map(String::as_str)
        .filter(|p| model.frame_index(p).is_ok())
        .collect();
    let robot = v.add_robot(model, Isometry3::identity(), &drawn)?;
    let t: Vec<f64> = file.samples.iter().map(|s| s.t).collect();
    let q: Vec<f64> = file
        .samples
        .iter()
        .flat_map(|s| s.q_rad.iter().copied())
        .collect();
    v.add_motion(robot, "executed", &joints, &t, &q)?;
    if let Some(k) = &file.knowledge {
        v.note(format!(
            "{} ({} joints), known by {k}",
            model.name,
            joints.len()
        ));
    }
    for p in &file.points {
        let predicted: Vec<[f64; 3]> = file
            .samples
            .iter()
            .map(|s| {
                s.points_mm
                    .get(p)
                    .map(|x| [x[0] * 1e-3, x[1] * 1e-3, x[2] * 1e-3])
            })
            .collect::<Option<_>>()
            .ok_or_else(|| Error::Invalid(format!("samples: point '{p}' is missing from one")))?;
        let truth = model
            .frame_index(p)
            .ok()
            .map(|f| true_path(model, &Isometry3::identity(), &joints, f, &q));
        if let Some(truth) = &truth {
            v.add_path(&format!("{p}, true"), TRUE_COLOUR, false, &t, truth)?;
        }
        v.add_path(
            &format!("{p}, as the model predicts"),
            PREDICTED_COLOUR,
            true,
            &t,
            &predicted,
        )?;
        if let Some(target) = file.targets_mm.get(p) {
            let g = [target[0] * 1e-3, target[1] * 1e-3, target[2] * 1e-3];
            v.add_goal(&format!("target of {p}"), g, None);
            if let Some(end) = truth.as_ref().and_then(|tr| tr.last()) {
                let miss =
                    ((end[0] - g[0]).powi(2) + (end[1] - g[1]).powi(2) + (end[2] - g[2]).powi(2))
                        .sqrt();
                v.note(format!(
                    "{p} ends {:.2} mm from its target (true body)",
                    miss * 1e3
                ));
            }
        }
    }
    Ok(v)
}
