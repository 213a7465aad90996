//! The forward models a PMP network relaxes through: joint space → effector space (the body) and
//! effector space → tool space (a tool). One interface for the learnt schema and the exact kinematics, so
//! every result can be computed both ways. Task space is in millimetres throughout.

use std::sync::Arc;

use nalgebra::DMatrix;

use crate::error::{Error, Result};
use crate::kinematics::{Chain, ChainWorkspace};
use crate::schema::compiled::{CompiledNetwork, CompiledWorkspace};
use crate::schema::mirror::MirroredSchema;
use crate::schema::{ChainSchema, ChainSchemaWorkspace, Network, Schema, SchemaMap};

/// What a learnt map evaluates: the paper's network (compiled for the relaxation) or a
/// kinematic-chain schema.
#[derive(Debug, Clone)]
pub enum Learnt {
    /// The paper's feed-forward network.
    Mlp {
        /// The network as trained (weights and input/output scaling).
        network: Arc<Network>,
        /// The same network compiled for fast evaluation with its Jacobian.
        compiled: Arc<CompiledNetwork>,
    },
    /// A kinematic-chain schema: learnt joint axes and points.
    Chain(Arc<ChainSchema>),
    /// A kinematic-chain schema plus a residual network whose outputs add to the chain's.
    Hybrid {
        /// The chain part.
        chain: Arc<ChainSchema>,
        /// The residual network, compiled.
        compiled: Arc<CompiledNetwork>,
    },
}

/// A learnt schema used as a map, with sign flips on inputs and outputs (the mirror rule).
#[derive(Debug, Clone)]
pub struct LearntMap {
    /// The schema evaluated.
    pub learnt: Learnt,
    /// The map's input k times `input_gains[k]` is the schema's input k: the unit conversion
    /// (a tool's inputs are hand positions in mm), with the sign of the mirror rule.
    pub input_gains: Vec<f64>,
    /// The schema's output k times `output_gains[k]` is the map's output k in mm: the unit
    /// conversion, with the sign of the mirror rule.
    pub output_gains: Vec<f64>,
    /// The map's input names (joints, or a tool's hand coordinates), in input order.
    pub inputs: Vec<String>,
    /// Point names, one per three outputs.
    pub points: Vec<String>,
}

impl LearntMap {
    /// The map of `schema`: inputs in rad (mm for a tool's hand positions) and outputs in mm,
    /// whatever units the schema was learnt in.
    pub fn from_schema(schema: &Schema) -> Result<LearntMap> {
        let n = schema.n_inputs();
        let m = schema.n_outputs();
        let unit = unit_to_mm(&schema.meta.output_unit)?;
        let input = input_gain(&schema.meta.input_unit)?;
        Ok(LearntMap {
            learnt: Learnt::of(schema),
            input_gains: vec![input; n],
            output_gains: vec![unit; m],
            inputs: schema.meta.joints.clone(),
            points: schema.points(),
        })
    }

    /// The mirror-image chain's map (iCub: a right-arm schema driving the left arm).
    pub fn mirrored(mirror: &MirroredSchema) -> Result<LearntMap> {
        let schema = &mirror.schema;
        let unit = unit_to_mm(&schema.meta.output_unit)?;
        let input = input_gain(&schema.meta.input_unit)?;
        let output_gains = (0..schema.n_outputs())
            .map(|k| if k % 3 == 1 { -unit } else { unit })
            .collect();
        Ok(LearntMap {
            learnt: Learnt::of(schema),
            input_gains: mirror.input_signs.iter().map(|s| s * input).collect(),
            output_gains,
            inputs: mirror.joints.clone(),
            points: schema.points(),
        })
    }

    /// Number of inputs (joints, or hand coordinates for a tool).
    pub fn n_inputs(&self) -> usize {
        self.input_gains.len()
    }

    /// Number of outputs: three (mm) per point.
    pub fn n_outputs(&self) -> usize {
        self.output_gains.len()
    }
}

impl Learnt {
    fn of(schema: &Schema) -> Learnt {
        match &schema.map {
            SchemaMap::Mlp(net) => Learnt::Mlp {
                network: Arc::new(net.clone()),
                compiled: Arc::new(CompiledNetwork::new(net)),
            },
            SchemaMap::Chain(c) => Learnt::Chain(Arc::new(c.clone())),
            SchemaMap::Hybrid(h) => Learnt::Hybrid {
                chain: Arc::new(h.chain.clone()),
                compiled: Arc::new(CompiledNetwork::new(&h.residual)),
            },
        }
    }
}

/// Factor from the map's input unit (rad for joints, mm for positions) to the schema's.
fn input_gain(unit: &str) -> Result<f64> {
    match unit {
        "rad" | "mm" => Ok(1.0),
        "m" => Ok(1e-3),
        other => Err(Error::Invalid(format!(
            "schema input unit '{other}' is not one of rad, m, mm"
        ))),
    }
}

fn unit_to_mm(unit: &str) -> Result<f64> {
    match unit {
        "m" => Ok(1000.0),
        "mm" => Ok(1.0),
        other => Err(Error::Invalid(format!(
            "schema output unit '{other}' is not one of m, mm"
        ))),
    }
}

/// An exact affine map `x = M u + c` (e.g. the grip of a two-handed tool: right hand minus left).
#[derive(Debug, Clone)]
pub struct AffineMap {
    /// The matrix M (outputs × inputs).
    pub matrix: DMatrix<f64>,
    /// The offset c (mm), one per output.
    pub offset: Vec<f64>,
    /// Input names, one per column of M.
    pub inputs: Vec<String>,
    /// Point names, one per three rows of M.
    pub points: Vec<String>,
}

/// Joint space (or hand space, for a tool) → point positions in mm.
#[derive(Debug, Clone)]
pub enum BodyMap {
    /// An exact affine map.
    Affine(AffineMap),
    /// The true kinematics of a chain (its points; metres converted to mm).
    Exact(Chain),
    /// A learnt schema (or a learnt tool).
    Learnt(LearntMap),
}

/// Scratch state of one map's evaluation.
#[derive(Debug, Clone)]
pub enum MapWorkspace {
    /// An affine map, whose Jacobian is its constant matrix.
    Affine {
        /// The Jacobian (mm per input unit), the map's matrix.
        jac: DMatrix<f64>,
    },
    /// The exact kinematics of a chain.
    Exact {
        /// The chain's forward-kinematics workspace.
        ws: ChainWorkspace,
        /// The Jacobian (mm/rad).
        jac: DMatrix<f64>,
    },
    /// A learnt schema.
    Learnt {
        /// The schema's own workspace.
        ws: LearntWorkspace,
        /// The schema's input: the map's input times the input gains.
        input: Vec<f64>,
        /// The schema's Jacobian rows before the gains, row-major (outputs × inputs).
        rows: Vec<f64>,
        /// The map's Jacobian (mm per input unit).
        jac: DMatrix<f64>,
    },
}

/// Scratch state of a learnt map's schema.
#[derive(Debug, Clone)]
pub enum LearntWorkspace {
    /// Workspace of the paper's compiled network.
    Mlp(CompiledWorkspace),
    /// Workspace of a kinematic-chain schema.
    Chain(ChainSchemaWorkspace),
    /// The chain's, the residual network's, and the residual's positions and Jacobian rows.
    Hybrid(ChainSchemaWorkspace, CompiledWorkspace, Vec<f64>, Vec<f64>),
}

impl BodyMap {
    /// Number of inputs: joints, or a tool's hand coordinates (three per hand point).
    pub fn n_inputs(&self) -> usize {
        match self {
            BodyMap::Affine(a) => a.matrix.ncols(),
            BodyMap::Exact(c) => c.dof(),
            BodyMap::Learnt(l) => l.n_inputs(),
        }
    }

    /// Number of outputs: three (mm) per point.
    pub fn n_outputs(&self) -> usize {
        match self {
            BodyMap::Affine(a) => a.matrix.nrows(),
            BodyMap::Exact(c) => c.n_outputs(),
            BodyMap::Learnt(l) => l.n_outputs(),
        }
    }

    /// The input names (joints, or a tool's hand coordinates), in input order.
    pub fn input_names(&self) -> Vec<String> {
        match self {
            BodyMap::Affine(a) => a.inputs.clone(),
            BodyMap::Exact(c) => c.joint_names().map(str::to_string).collect(),
            BodyMap::Learnt(l) => l.inputs.clone(),
        }
    }

    /// The names of the points the map gives, one per three outputs.
    pub fn point_names(&self) -> Vec<String> {
        match self {
            BodyMap::Affine(a) => a.points.clone(),
            BodyMap::Exact(c) => c.point_names().map(str::to_string).collect(),
            BodyMap::Learnt(l) => l.points.clone(),
        }
    }

    /// Whether the map is known exactly (not learnt).
    pub fn is_exact(&self) -> bool {
        !matches!(self, BodyMap::Learnt(_))
    }

    /// A workspace sized for this map, for [`BodyMap::eval`] and [`BodyMap::positions`].
    pub fn workspace(&self) -> MapWorkspace {
        let (m, n) = (self.n_outputs(), self.n_inputs());
        match self {
            BodyMap::Affine(a) => MapWorkspace::Affine {
                jac: a.matrix.clone(),
            },
            BodyMap::Exact(c) => MapWorkspace::Exact {
                ws: c.workspace(),
                jac: DMatrix::zeros(m, n),
            },
            BodyMap::Learnt(l) => MapWorkspace::Learnt {
                ws: match &l.learnt {
                    Learnt::Mlp { compiled, .. } => LearntWorkspace::Mlp(compiled.workspace()),
                    Learnt::Chain(c) => LearntWorkspace::Chain(c.workspace()),
                    Learnt::Hybrid { chain, compiled } => LearntWorkspace::Hybrid(
                        chain.workspace(),
                        compiled.workspace(),
                        vec![0.0; m],
                        vec![0.0; m * n],
                    ),
                },
                input: vec![0.0; n],
                rows: vec![0.0; m * n],
                jac: DMatrix::zeros(m, n),
            },
        }
    }

    /// Positions `x` (mm) and the Jacobian (mm per input unit), left in the workspace.
    pub fn eval<'w>(
        &self,
        mws: &'w mut MapWorkspace,
        q: &[f64],
        x: &mut [f64],
    ) -> Result<&'w DMatrix<f64>> {
        match (self, mws) {
            (BodyMap::Affine(a), MapWorkspace::Affine { jac }) => {
                affine(a, q, x);
                Ok(jac)
            }
            (BodyMap::Exact(c), MapWorkspace::Exact { ws, jac }) => {
                c.jacobian(ws, q, x, jac)?;
                for v in x.iter_mut() {
                    *v *= 1000.0;
                }
                *jac *= 1000.0;
                Ok(jac)
            }
            (
                BodyMap::Learnt(l),
                MapWorkspace::Learnt {
                    ws,
                    input,
                    rows,
                    jac,
                },
            ) => {
                for ((u, v), s) in input.iter_mut().zip(q).zip(&l.input_gains) {
                    *u = v * s;
                }
                match (&l.learnt, ws) {
                    (Learnt::Mlp { compiled, .. }, LearntWorkspace::Mlp(ws)) => {
                        compiled.jacobian(ws, input, x, rows)
                    }
                    (Learnt::Chain(c), LearntWorkspace::Chain(ws)) => {
                        c.jacobian(ws, input, x, rows)
                    }
                    (
                        Learnt::Hybrid { chain, compiled },
                        LearntWorkspace::Hybrid(cw, nw, rx, rj),
                    ) => {
                        chain.jacobian(cw, input, x, rows);
                        compiled.jacobian(nw, input, rx, rj);
                        for (a, b) in x.iter_mut().zip(rx.iter()) {
                            *a += b;
                        }
                        for (a, b) in rows.iter_mut().zip(rj.iter()) {
                            *a += b;
                        }
                    }
                    _ => return Err(mismatch()),
                }
                let n = input.len();
                for (r, g) in l.output_gains.iter().enumerate() {
                    x[r] *= g;
                    for (c, s) in l.input_gains.iter().enumerate() {
                        jac[(r, c)] = rows[r * n + c] * g * s;
                    }
                }
                Ok(jac)
            }
            _ => Err(mismatch()),
        }
    }

    /// Positions only (mm).
    pub fn positions(&self, mws: &mut MapWorkspace, q: &[f64], x: &mut [f64]) -> Result<()> {
        match (self, mws) {
            (BodyMap::Affine(a), MapWorkspace::Affine { .. }) => {
                affine(a, q, x);
                Ok(())
            }
            (BodyMap::Exact(c), MapWorkspace::Exact { ws, .. }) => {
                c.positions(ws, q, x)?;
                for v in x.iter_mut() {
                    *v *= 1000.0;
                }
                Ok(())
            }
            (BodyMap::Learnt(l), MapWorkspace::Learnt { ws, input, .. }) => {
                for ((u, v), s) in input.iter_mut().zip(q).zip(&l.input_gains) {
                    *u = v * s;
                }
                match (&l.learnt, ws) {
                    (Learnt::Mlp { compiled, .. }, LearntWorkspace::Mlp(ws)) => {
                        compiled.forward(ws, input, x)
                    }
                    (Learnt::Chain(c), LearntWorkspace::Chain(ws)) => c.forward(ws, input, x),
                    (
                        Learnt::Hybrid { chain, compiled },
                        LearntWorkspace::Hybrid(cw, nw, rx, _),
                    ) => {
                        chain.forward(cw, input, x);
                        compiled.forward(nw, input, rx);
                        for (a, b) in x.iter_mut().zip(rx.iter()) {
                            *a += b;
                        }
                    }
                    _ => return Err(mismatch()),
                }
                for (r, g) in l.output_gains.iter().enumerate() {
                    x[r] *= g;
                }
                Ok(())
            }
            _ => Err(mismatch()),
        }
    }
}

fn mismatch() -> Error {
    Error::Invalid("internal: a map evaluated with another map's workspace".into())
}

fn affine(a: &AffineMap, u: &[f64], x: &mut [f64]) {
    for (r, v) in x.iter_mut().enumerate() {
        *v = a.offset[r] + (0..u.len()).map(|c| a.matrix[(r, c)] * u[c]).sum::<f64>();
    }
}
