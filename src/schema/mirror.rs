//! One half of the body serves the other by mirror symmetry, as the robot file's `[arms]`
//! declares it: for the iCub (facts/kinematics.md §1.7), the left palm at (pitch, roll, yaw,
//! arm) equals diag(1, −1, 1) times the right palm at (pitch, −roll, −yaw, arm). A schema learnt
//! on one side drives the other through this map.

use nalgebra::DMatrix;

use super::file::Schema;
use super::mlp::NetWorkspace;
use crate::error::{Error, Result};
use crate::kinematics::{Model, TwoArms};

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
    /// A schema of one arm (with or without the torso) drives the other arm, by the mirror rule
    /// `model`'s description declares (`[arms]` with `mirror_negates`): the negated joints
    /// change sign, the other joints keep theirs, and y is mirrored. For the iCub, torso roll
    /// and yaw change sign.
    pub fn other_arm(schema: Schema, model: &Model) -> Result<MirroredSchema> {
        let arms = model.two_arms()?;
        let negates = arms.mirror_negates.as_ref().ok_or_else(|| {
            Error::Invalid(format!(
                "robot '{}' declares no mirror rule for its arms (mirror_negates in [arms]): \
                 each arm needs its own schema",
                model.name
            ))
        })?;
        let joints = &schema.meta.joints;
        if schema.meta.robot != model.name || !joints.iter().any(|j| arms.side_of(j).is_some()) {
            return Err(Error::Invalid(format!(
                "the mirror rule is robot '{}''s arms'; schema is for robot '{}' with joints [{}]",
                model.name,
                schema.meta.robot,
                joints.join(", ")
            )));
        }
        let input_signs = joints
            .iter()
            .map(|j| if negates.contains(j) { -1.0 } else { 1.0 })
            .collect();
        let mirrored: Vec<String> = joints.iter().map(|j| arms.mirrored_name(j)).collect();
        let mut schema = schema;
        schema.meta.outputs = schema
            .meta
            .outputs
            .iter()
            .map(|o| mirrored_output(arms, o))
            .collect();
        // The chain of the mirrored joints, where the description names one.
        if let Some(c) = model.chains.iter().find(|c| c.joints == mirrored) {
            schema.meta.chain = c.name.clone();
        }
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

/// An output's name on the other side: `point_x` becomes `other_point_x`.
fn mirrored_output(arms: &TwoArms, output: &str) -> String {
    match output.rsplit_once('_') {
        Some((point, axis @ ("x" | "y" | "z"))) => format!("{}_{axis}", arms.mirrored_name(point)),
        _ => arms.mirrored_name(output),
    }
}
