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

/// Colour of a hand's true path on a translucent layer (an alternative, a first plan).
pub const OTHER_TRUE_COLOUR: &str = "#7fa8ff";
/// Colour of its predicted path.
pub const OTHER_PREDICTED_COLOUR: &str = "#c3a6ff";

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
    let mut v = View::new(title);
    let robot = v.add_robot(model, Isometry3::identity(), &drawn_points(model, file))?;
    add_reach(&mut v, robot, model, file, "executed", "")?;
    Ok(v)
}

/// The file's points the model has as frames: those the page draws links to.
pub fn drawn_points<'a>(model: &Model, file: &'a TrajectoryFile) -> Vec<&'a str> {
    file.points
        .iter()
        .map(String::as_str)
        .filter(|p| model.frame_index(p).is_ok())
        .collect()
}

/// Adds a recorded reach of `robot` (the view's robot drawn from `model`) on motion layer
/// `layer`: its motion, each point's true and predicted paths, its targets and how close it came.
/// `label` prefixes the legend's entries (empty for a view of one reach).
pub fn add_reach(
    v: &mut View,
    robot: super::RobotId,
    model: &Model,
    file: &TrajectoryFile,
    layer: &str,
    label: &str,
) -> Result<()> {
    file.validate()?;
    let joints = joint_indices(model, &file.joints).map_err(|e| {
        Error::Invalid(format!(
            "the trajectory's joints and robot '{}': {e}",
            model.name
        ))
    })?;
    let t: Vec<f64> = file.samples.iter().map(|s| s.t).collect();
    let q: Vec<f64> = file
        .samples
        .iter()
        .flat_map(|s| s.q_rad.iter().copied())
        .collect();
    v.add_motion(robot, layer, &joints, &t, &q)?;
    if let Some(k) = &file.knowledge {
        v.note(format!(
            "{label}{} ({} joints), known by {k}",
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
        let (true_colour, predicted_colour) = if layer == "executed" {
            (TRUE_COLOUR, PREDICTED_COLOUR)
        } else {
            (OTHER_TRUE_COLOUR, OTHER_PREDICTED_COLOUR)
        };
        if let Some(truth) = &truth {
            v.add_path(&format!("{label}{p}, true"), true_colour, false, &t, truth)?;
        }
        v.add_path(
            &format!("{label}{p}, as the model predicts"),
            predicted_colour,
            true,
            &t,
            &predicted,
        )?;
        if let Some(b) = file.trusted_box_mm.get(p) {
            let (lo, hi) = (
                [b[0] * 1e-3, b[2] * 1e-3, b[4] * 1e-3],
                [b[1] * 1e-3, b[3] * 1e-3, b[5] * 1e-3],
            );
            if !v.volumes.iter().any(|x| x.min == lo && x.max == hi) {
                v.add_volume(&format!("where {p}'s schema was learnt (trusted)"), lo, hi)?;
            }
        }
        if let Some(target) = file.targets_mm.get(p) {
            let g = [target[0] * 1e-3, target[1] * 1e-3, target[2] * 1e-3];
            if !v.goals.iter().any(|x| x.position == g) {
                v.add_goal(&format!("target of {p}"), g, None);
            }
            if let Some(end) = truth.as_ref().and_then(|tr| tr.last()) {
                let miss =
                    ((end[0] - g[0]).powi(2) + (end[1] - g[1]).powi(2) + (end[2] - g[2]).powi(2))
                        .sqrt();
                v.note(format!(
                    "{label}{p} ends {:.2} mm from its target (true body)",
                    miss * 1e3
                ));
            }
        }
    }
    Ok(())
}
