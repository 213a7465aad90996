//! A chain: the joints a computation drives and the effector points it reads, over a shared model.

use std::sync::Arc;

use nalgebra::{DMatrix, Isometry3, Point3, Vector3};

use super::model::{Limits, Model};
use crate::error::{Error, Result};

/// Joints (inputs) and points (outputs) of one kinematic computation. Immutable; cheap to clone.
#[derive(Debug, Clone)]
pub struct Chain {
    model: Arc<Model>,
    name: String,
    /// Model joint index of each chain input.
    joints: Vec<usize>,
    /// Model frame index of each effector point.
    points: Vec<usize>,
    /// `moves[p * dof + c]`: does chain joint `c` move point `p`?
    moves: Vec<bool>,
}

/// Scratch state of a chain computation, reused between calls so the hot path does not allocate.
#[derive(Debug, Clone)]
pub struct ChainWorkspace {
    /// Full model posture; joints outside the chain keep the value they hold here.
    pub posture: Vec<f64>,
    poses: Vec<Isometry3<f64>>,
}

impl ChainWorkspace {
    /// Joint frame poses of the last forward pass (model joint order).
    pub fn joint_poses(&self) -> &[Isometry3<f64>] {
        &self.poses
    }
}

impl Chain {
    /// The chain the model file names `name`.
    pub fn named(model: Arc<Model>, name: &str) -> Result<Chain> {
        let spec = model.chain_spec(name)?.clone();
        let joints: Vec<&str> = spec.joints.iter().map(String::as_str).collect();
        let points: Vec<&str> = spec.points.iter().map(String::as_str).collect();
        Chain::new(model, name, &joints, &points)
    }

    /// A chain of any joints and points of the model, in the order given.
    pub fn new(model: Arc<Model>, name: &str, joints: &[&str], points: &[&str]) -> Result<Chain> {
        if joints.is_empty() || points.is_empty() {
            return Err(Error::Invalid(format!(
                "chain '{name}' needs at least one joint and one point"
            )));
        }
        // Linear in the joints (a 100,000-joint chain builds in milliseconds): names are
        // looked up once, and each point's ancestors are walked once.
        let by_name: std::collections::HashMap<&str, usize> = model
            .joints
            .iter()
            .enumerate()
            .map(|(i, j)| (j.name.as_str(), i))
            .collect();
        let mut listed = vec![false; model.joints.len()];
        let mut chain_joints = Vec::with_capacity(joints.len());
        for j in joints {
            let &i = by_name.get(j).ok_or_else(|| model.no_joint(j))?;
            if std::mem::replace(&mut listed[i], true) {
                return Err(Error::Invalid(format!(
                    "chain '{name}' lists joint '{j}' twice"
                )));
            }
            chain_joints.push(i);
        }
        let joints = chain_joints;
        let points = points
            .iter()
            .map(|p| model.frame_index(p))
            .collect::<Result<Vec<_>>>()?;
        let mut moves = Vec::with_capacity(points.len() * joints.len());
        let mut ancestor = vec![false; model.joints.len()];
        for &p in &points {
            ancestor.fill(false);
            let mut cur = model.frames[p].parent;
            while let Some(j) = cur {
                ancestor[j] = true;
                cur = model.joints[j].parent;
            }
            moves.extend(joints.iter().map(|&j| ancestor[j]));
        }
        Ok(Chain {
            model,
            name: name.to_string(),
            joints,
            points,
            moves,
        })
    }

    /// The same joints with another selection of effector points.
    pub fn with_points(&self, points: &[&str]) -> Result<Chain> {
        let joints: Vec<&str> = self.joint_names().collect();
        Chain::new(self.model.clone(), &self.name, &joints, points)
    }

    /// The main effector its description names for this chain (the chain's first point in the
    /// robot file or URDF), whichever points this chain carries; `None` when the description
    /// has no chain of this name.
    pub fn main_effector(&self) -> Option<&str> {
        let spec = self.model.chain_spec(&self.name).ok()?;
        spec.points.first().map(String::as_str)
    }

    /// The model the chain computes over.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }
    /// The chain's name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Number of joints the chain drives (its inputs).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }
    /// Number of effector points (its outputs are three coordinates each).
    pub fn n_points(&self) -> usize {
        self.points.len()
    }
    /// Number of outputs: three coordinates per point.
    pub fn n_outputs(&self) -> usize {
        3 * self.points.len()
    }
    /// Model joint indices of the chain inputs.
    pub fn joint_indices(&self) -> &[usize] {
        &self.joints
    }
    /// Model frame indices of the chain's points.
    pub fn point_indices(&self) -> &[usize] {
        &self.points
    }
    /// Where the chain's joints rest: each where the robot file's `[start]` puts it, else at
    /// the middle of its range.
    pub fn start_posture(&self) -> Vec<f64> {
        self.joints
            .iter()
            .map(|&j| {
                let joint = &self.model.joints[j];
                joint.start.unwrap_or(joint.range().mid())
            })
            .collect()
    }
    /// Names of the chain's joints, in input order.
    pub fn joint_names(&self) -> impl Iterator<Item = &str> {
        self.joints
            .iter()
            .map(|&j| self.model.joints[j].name.as_str())
    }
    /// Names of the effector points, in output order.
    pub fn point_names(&self) -> impl Iterator<Item = &str> {
        self.points
            .iter()
            .map(|&p| self.model.frames[p].name.as_str())
    }
    /// Position limits (or sampling range for continuous joints) of each input.
    pub fn limits(&self) -> Vec<Limits> {
        self.joints
            .iter()
            .map(|&j| self.model.joints[j].range())
            .collect()
    }

    /// A workspace with every joint at its home position.
    pub fn workspace(&self) -> ChainWorkspace {
        ChainWorkspace {
            posture: self.model.home(),
            poses: vec![Isometry3::identity(); self.model.dof()],
        }
    }

    /// Check length and finiteness of a joint vector.
    pub fn check_joints(&self, q: &[f64]) -> Result<()> {
        if q.len() != self.dof() {
            return Err(Error::JointCount {
                chain: self.name.clone(),
                expected: self.dof(),
                got: q.len(),
                names: self.joint_names().collect::<Vec<_>>().join(", "),
            });
        }
        for (&v, &j) in q.iter().zip(&self.joints) {
            if !v.is_finite() {
                return Err(Error::NonFinite {
                    joint: self.model.joints[j].name.clone(),
                    value: v,
                });
            }
        }
        Ok(())
    }

    /// [`Chain::check_joints`], and every value inside its joint's limits.
    pub fn check_limits(&self, q: &[f64]) -> Result<()> {
        self.check_joints(q)?;
        for (&v, &j) in q.iter().zip(&self.joints) {
            let joint = &self.model.joints[j];
            if let Some(l) = joint.limits
                && !l.contains(v)
            {
                return Err(Error::OutsideLimits {
                    joint: joint.name.clone(),
                    value: v,
                    min: l.min,
                    max: l.max,
                    unit: joint.kind.unit(),
                });
            }
        }
        Ok(())
    }

    fn forward(&self, ws: &mut ChainWorkspace, q: &[f64]) -> Result<()> {
        self.check_joints(q)?;
        if ws.posture.len() != self.model.dof() || ws.poses.len() != self.model.dof() {
            return Err(Error::Shape {
                what: "workspace of another model",
                expected: format!("{} joints", self.model.dof()),
                got: format!("{}", ws.posture.len()),
            });
        }
        for (&v, &j) in q.iter().zip(&self.joints) {
            ws.posture[j] = v;
        }
        self.model.forward_joints(&ws.posture, &mut ws.poses);
        Ok(())
    }

    /// Effector positions (root frame, m), three per point, written to `out`.
    pub fn positions(&self, ws: &mut ChainWorkspace, q: &[f64], out: &mut [f64]) -> Result<()> {
        check_len("positions buffer", self.n_outputs(), out.len())?;
        self.forward(ws, q)?;
        for (k, &p) in self.points.iter().enumerate() {
            let t = self.model.frame_pose(p, &ws.poses).translation.vector;
            out[3 * k..3 * k + 3].copy_from_slice(t.as_slice());
        }
        Ok(())
    }

    /// Full poses of the effector frames.
    pub fn poses(
        &self,
        ws: &mut ChainWorkspace,
        q: &[f64],
        out: &mut [Isometry3<f64>],
    ) -> Result<()> {
        check_len("poses buffer", self.n_points(), out.len())?;
        self.forward(ws, q)?;
        for (o, &p) in out.iter_mut().zip(&self.points) {
            *o = self.model.frame_pose(p, &ws.poses);
        }
        Ok(())
    }

    /// Effector positions and the analytic position Jacobian d(positions)/dq,
    /// a (3·points × dof) matrix.
    pub fn jacobian(
        &self,
        ws: &mut ChainWorkspace,
        q: &[f64],
        positions: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) -> Result<()> {
        if jac.shape() != (self.n_outputs(), self.dof()) {
            return Err(Error::Shape {
                what: "Jacobian matrix",
                expected: format!("{}x{}", self.n_outputs(), self.dof()),
                got: format!("{}x{}", jac.nrows(), jac.ncols()),
            });
        }
        self.positions(ws, q, positions)?;
        let dof = self.dof();
        for k in 0..self.points.len() {
            let p = Point3::new(positions[3 * k], positions[3 * k + 1], positions[3 * k + 2]);
            for (c, &j) in self.joints.iter().enumerate() {
                let col: Vector3<f64> = if self.moves[k * dof + c] {
                    let pose = &ws.poses[j];
                    let joint = &self.model.joints[j];
                    let axis = pose.rotation * joint.axis.into_inner();
                    if joint.kind.is_rotational() {
                        axis.cross(&(p - Point3::from(pose.translation.vector)))
                    } else {
                        axis
                    }
                } else {
                    Vector3::zeros()
                };
                jac.fixed_view_mut::<3, 1>(3 * k, c).copy_from(&col);
            }
        }
        Ok(())
    }
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(Error::Shape {
            what,
            expected: expected.to_string(),
            got: got.to_string(),
        })
    }
}
