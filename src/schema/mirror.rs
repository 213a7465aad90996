//! One half of the body serves the other by mirror symmetry (facts/kinematics.md §1.7): for the
//! iCub, the left palm at (pitch, roll, yaw, arm) equals diag(1, −1, 1) times the right palm at
//! (pitch, −roll, −yaw, arm). A schema learnt on one side drives the other through this map.

use nalgebra::DMatrix;

use super::file::Schema;
use super::network::NetWorkspace;
use crate::error::{Error, Result};

/// A schema used for the mirror-image chain: inputs whose sign flips, outputs mirrored in y.
#[derive(Debug, Clone)]
pub struct MirroredSchema {
    /// The schema learnt on the other side of the body.
    pub schema: Schema,
    /// ±1 per input: the mirrored chain's joint value times this is the schema's input.
    pub input_signs: Vec<f64>,
    /// Joint names of the mirrored chain, in input order.
    pub joints: Vec<String>,
}

impl MirroredSchema {
    /// The iCub rule: a right (or left) arm + torso schema drives the other arm + torso. Torso roll
    /// and yaw change sign, arm joints keep theirs, and y is mirrored.
    pub fn icub_other_arm(schema: Schema) -> Result<MirroredSchema> {
        let joints = &schema.meta.joints;
        let swap = |j: &str| {
            if let Some(rest) = j.strip_prefix("r_") {
                format!("l_{rest}")
            } else if let Some(rest) = j.strip_prefix("l_") {
                format!("r_{rest}")
            } else {
                j.to_string()
            }
        };
        if !schema.meta.robot.starts_with("icub")
            || !joints
                .iter()
                .any(|j| j.starts_with("r_") || j.starts_with("l_"))
        {
            return Err(Error::Invalid(format!(
                "the mirror rule is the iCub's; schema is for robot '{}' with joints [{}]",
                schema.meta.robot,
                joints.join(", ")
            )));
        }
        let input_signs = joints
            .iter()
            .map(|j| {
                if j == "torso_roll" || j == "torso_yaw" {
                    -1.0
                } else {
                    1.0
                }
            })
            .collect();
        let mirrored: Vec<String> = joints.iter().map(|j| swap(j)).collect();
        let mut schema = schema;
        schema.meta.outputs = schema.meta.outputs.iter().map(|o| swap(o)).collect();
        schema.meta.chain = swap_side(&schema.meta.chain);
        Ok(MirroredSchema {
            schema,
            input_signs,
            joints: mirrored,
        })
    }

    fn mirrored_input(&self, q: &[f64], buf: &mut [f64]) {
        for ((b, v), s) in buf.iter_mut().zip(q).zip(&self.input_signs) {
            *b = v * s;
        }
    }

    /// Positions of the mirrored chain's points at its joint vector `q`; `buf` holds the
    /// schema's input (one per joint). An MLP schema's; see [`crate::pmp::LearntMap::mirrored`]
    /// for either kind.
    pub fn forward(
        &self,
        ws: &mut NetWorkspace,
        q: &[f64],
        buf: &mut [f64],
        x: &mut [f64],
    ) -> Result<()> {
        self.mirrored_input(q, buf);
        self.schema.mlp()?.forward(ws, buf, x);
        for p in x.chunks_exact_mut(3) {
            p[1] = -p[1];
        }
        Ok(())
    }

    /// Positions and the Jacobian of the mirrored chain: `M J(Sq) S`, with M = diag(1, −1, 1)
    /// per point and S the input signs.
    pub fn jacobian(
        &self,
        ws: &mut NetWorkspace,
        q: &[f64],
        buf: &mut [f64],
        x: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) -> Result<()> {
        self.mirrored_input(q, buf);
        self.schema.mlp()?.jacobian(ws, buf, x, jac);
        for (r, p) in x.chunks_exact_mut(3).enumerate() {
            p[1] = -p[1];
            jac.row_mut(3 * r + 1).neg_mut();
        }
        for (c, s) in self.input_signs.iter().enumerate() {
            if *s < 0.0 {
                jac.column_mut(c).neg_mut();
            }
        }
        Ok(())
    }
}

fn swap_side(chain: &str) -> String {
    if chain.contains("right") {
        chain.replace("right", "left")
    } else {
        chain.replace("left", "right")
    }
}
