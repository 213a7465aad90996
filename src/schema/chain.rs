//! The kinematic-chain schema (SPEC §9): a network whose units are the body's joints.
//!
//! Unit i is a rotation by q_i about a learnt unit axis w_i through a learnt point p_i (or a
//! translation by q_i along w_i for a prismatic joint), all given in the base frame at q = 0.
//! The units apply in chain order to learnt effector points (the product of exponentials,
//! Brockett 1984):
//!
//! ```text
//! x(q) = T_1(q_1) ∘ … ∘ T_k(q_k) (x0),   T_i(q)(v) = R(w_i, q)(v − p_i) + p_i
//! ```
//!
//! where k is the number of leading joints that carry the point. It knows only the number, order
//! and type of the joints; everything else is learnt ([`super::chain_fit`]). Its Jacobian with
//! respect to the joints is exact: column i is w'_i × (x − p'_i), with w'_i and p'_i the axis
//! and point of unit i moved by the units before it.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::kinematics::{Chain, JointKind};

/// How a joint unit moves: the one thing the chain schema is told about each joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnitKind {
    /// Rotation about a learnt axis through a learnt point (revolute and continuous joints).
    Revolute,
    /// Translation along a learnt axis.
    Prismatic,
}

impl UnitKind {
    /// The unit kind of a description's joint.
    pub fn of(kind: JointKind) -> UnitKind {
        if kind.is_rotational() {
            UnitKind::Revolute
        } else {
            UnitKind::Prismatic
        }
    }

    /// Learnt numbers of a unit of this kind (axis, and point for a rotation).
    pub fn n_params(self) -> usize {
        match self {
            UnitKind::Revolute => 6,
            UnitKind::Prismatic => 3,
        }
    }
}

/// One joint of the chain schema, in the base frame at q = 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointUnit {
    /// Whether the unit rotates about its axis or translates along it.
    pub kind: UnitKind,
    /// Unit axis of rotation or translation.
    pub axis: Vector3<f64>,
    /// A point on the rotation axis (unused by a prismatic unit; kept at zero there).
    pub point: Vector3<f64>,
}

/// An effector point of the chain schema.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EffectorUnit {
    /// Position at q = 0, base frame.
    pub point: Vector3<f64>,
    /// How many leading joint units carry the point (the link it is fixed to).
    pub moved_by: usize,
}

/// A learnt kinematic chain: joint units in chain order and the effector points they carry.
/// Positions are in metres, joint values in rad (m for a prismatic joint).
#[derive(Debug, Clone, PartialEq)]
pub struct ChainSchema {
    /// The joint units in chain order, one per joint (input).
    pub joints: Vec<JointUnit>,
    /// The effector points whose positions are the schema's outputs, three coordinates each.
    pub effectors: Vec<EffectorUnit>,
}

/// A rigid motion `v ↦ R v + t`.
#[derive(Debug, Clone, Copy)]
struct Rigid {
    r: Matrix3<f64>,
    t: Vector3<f64>,
}

impl Rigid {
    const IDENTITY: Rigid = Rigid {
        r: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        t: Vector3::new(0.0, 0.0, 0.0),
    };

    fn apply(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.r * v + self.t
    }

    /// `self ∘ other`.
    fn then(&self, other: &Rigid) -> Rigid {
        Rigid {
            r: self.r * other.r,
            t: self.r * other.t + self.t,
        }
    }
}

/// Rodrigues' rotation about unit `w` by `theta`.
fn rotation(w: &Vector3<f64>, theta: f64) -> Matrix3<f64> {
    let (s, c) = theta.sin_cos();
    let k = w.cross_matrix();
    Matrix3::identity() + k * s + k * k * (1.0 - c)
}

/// Scratch state of a chain-schema evaluation: the units' motions at the last posture.
#[derive(Debug, Clone)]
pub struct ChainSchemaWorkspace {
    /// `cumulative[i]` = T_1 ∘ … ∘ T_i (`cumulative[0]` the identity).
    cumulative: Vec<Rigid>,
    /// The rotation of each unit alone at the last posture.
    unit_rotation: Vec<Matrix3<f64>>,
}

impl ChainSchema {
    /// Number of joints (inputs).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Number of outputs: three per effector point.
    pub fn n_outputs(&self) -> usize {
        3 * self.effectors.len()
    }

    /// Number of learnt numbers (axes, points on them, effector points).
    pub fn n_params(&self) -> usize {
        self.joints.iter().map(|j| j.kind.n_params()).sum::<usize>() + 3 * self.effectors.len()
    }

    /// The chain schema that is exactly the description's chain (a warm start, or the
    /// reference a fit is judged against): axes and points of its joints at q = 0.
    pub fn of_chain(chain: &Chain) -> Result<ChainSchema> {
        let mut ws = chain.workspace();
        let q = vec![0.0; chain.dof()];
        let mut x = vec![0.0; chain.n_outputs()];
        chain.positions(&mut ws, &q, &mut x)?;
        let model = chain.model();
        let poses = ws.joint_poses();
        let joints = chain
            .joint_indices()
            .iter()
            .map(|&j| {
                let joint = &model.joints[j];
                let pose = &poses[j];
                let kind = UnitKind::of(joint.kind);
                JointUnit {
                    kind,
                    axis: pose.rotation * joint.axis.into_inner(),
                    point: match kind {
                        UnitKind::Revolute => pose.translation.vector,
                        UnitKind::Prismatic => Vector3::zeros(),
                    },
                }
            })
            .collect();
        // The joints that carry a point: in a serial chain, the prefix up to the last of them.
        let points: Vec<&str> = chain.point_names().collect();
        let effectors = (0..chain.n_points())
            .map(|p| -> Result<EffectorUnit> {
                let parent = model
                    .frame_index(points[p])
                    .map(|f| model.frames[f].parent)?;
                let moved_by = chain
                    .joint_indices()
                    .iter()
                    .rposition(|&j| model.is_ancestor(j, parent))
                    .map_or(0, |c| c + 1);
                Ok(EffectorUnit {
                    point: Vector3::new(x[3 * p], x[3 * p + 1], x[3 * p + 2]),
                    moved_by,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let s = ChainSchema { joints, effectors };
        s.validate()?;
        Ok(s)
    }

    /// Check shapes and values: unit axes, finite numbers, points carried by existing joints.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Invalid(format!("chain schema: {m}")));
        if self.joints.is_empty() || self.effectors.is_empty() {
            return bad("needs at least one joint and one effector point".into());
        }
        for (i, j) in self.joints.iter().enumerate() {
            if !(j.axis.iter().chain(j.point.iter()).all(|v| v.is_finite())) {
                return bad(format!("joint {i}: axis or point is not finite"));
            }
            if (j.axis.norm() - 1.0).abs() > 1e-6 {
                return bad(format!(
                    "joint {i}: axis has length {}, not 1",
                    j.axis.norm()
                ));
            }
        }
        for (e, p) in self.effectors.iter().enumerate() {
            if !p.point.iter().all(|v| v.is_finite()) {
                return bad(format!("effector {e}: point is not finite"));
            }
            if p.moved_by > self.dof() {
                return bad(format!(
                    "effector {e}: moved by {} joints, the chain has {}",
                    p.moved_by,
                    self.dof()
                ));
            }
        }
        Ok(())
    }

    /// Scratch state sized for this schema, to reuse across evaluations.
    pub fn workspace(&self) -> ChainSchemaWorkspace {
        ChainSchemaWorkspace {
            cumulative: vec![Rigid::IDENTITY; self.dof() + 1],
            unit_rotation: vec![Matrix3::identity(); self.dof()],
        }
    }

    fn move_units(&self, ws: &mut ChainSchemaWorkspace, q: &[f64]) {
        debug_assert_eq!(q.len(), self.dof());
        for (i, (u, &qi)) in self.joints.iter().zip(q).enumerate() {
            let motion = match u.kind {
                UnitKind::Revolute => {
                    let r = rotation(&u.axis, qi);
                    ws.unit_rotation[i] = r;
                    Rigid {
                        r,
                        t: u.point - r * u.point,
                    }
                }
                UnitKind::Prismatic => {
                    ws.unit_rotation[i] = Matrix3::identity();
                    Rigid {
                        r: Matrix3::identity(),
                        t: u.axis * qi,
                    }
                }
            };
            ws.cumulative[i + 1] = ws.cumulative[i].then(&motion);
        }
    }

    /// Effector positions (m), three per point.
    pub fn forward(&self, ws: &mut ChainSchemaWorkspace, q: &[f64], x: &mut [f64]) {
        self.move_units(ws, q);
        for (e, out) in self.effectors.iter().zip(x.chunks_exact_mut(3)) {
            let p = ws.cumulative[e.moved_by].apply(&e.point);
            out.copy_from_slice(p.as_slice());
        }
    }

    /// The rigid motion of each link at `q` from where it is at q = 0: entry k is what the
    /// first k units do together (entry 0 the identity), so a point or frame carried by the
    /// first k joints moves by entry k. Lengths in the schema's unit.
    pub fn link_motions(
        &self,
        ws: &mut ChainSchemaWorkspace,
        q: &[f64],
    ) -> Vec<nalgebra::Isometry3<f64>> {
        self.move_units(ws, q);
        ws.cumulative
            .iter()
            .map(|m| {
                let r = nalgebra::Rotation3::from_matrix(&m.r);
                nalgebra::Isometry3::from_parts(
                    nalgebra::Translation3::from(m.t),
                    nalgebra::UnitQuaternion::from_rotation_matrix(&r),
                )
            })
            .collect()
    }

    /// Positions and the exact joint Jacobian, `jac` row-major (3·points × dof, m per rad).
    pub fn jacobian(
        &self,
        ws: &mut ChainSchemaWorkspace,
        q: &[f64],
        x: &mut [f64],
        jac: &mut [f64],
    ) {
        self.forward(ws, q, x);
        let n = self.dof();
        for (k, e) in self.effectors.iter().enumerate() {
            let p = Vector3::new(x[3 * k], x[3 * k + 1], x[3 * k + 2]);
            for (i, u) in self.joints.iter().enumerate() {
                let col = if i < e.moved_by {
                    let before = &ws.cumulative[i];
                    let w = before.r * u.axis;
                    match u.kind {
                        UnitKind::Revolute => w.cross(&(p - before.apply(&u.point))),
                        UnitKind::Prismatic => w,
                    }
                } else {
                    Vector3::zeros()
                };
                for r in 0..3 {
                    jac[(3 * k + r) * n + i] = col[r];
                }
            }
        }
    }

    /// Positions and their derivatives with respect to the learnt numbers, in
    /// [`ChainSchema::params`] order; `dparams` row-major (3·points × n_params). An axis is
    /// differentiated along the directions that keep it unit (the component along itself is
    /// zero), as the fit moves it.
    pub fn param_jacobian(
        &self,
        ws: &mut ChainSchemaWorkspace,
        q: &[f64],
        x: &mut [f64],
        dparams: &mut [f64],
    ) {
        self.forward(ws, q, x);
        let np = self.n_params();
        dparams.fill(0.0);
        let eff_offset: usize = self.joints.iter().map(|j| j.kind.n_params()).sum();
        for (k, e) in self.effectors.iter().enumerate() {
            let xk = Vector3::new(x[3 * k], x[3 * k + 1], x[3 * k + 2]);
            let row = |r: usize| (3 * k + r) * np;
            let mut col = 0;
            for (i, u) in self.joints.iter().enumerate() {
                let width = u.kind.n_params();
                if i < e.moved_by {
                    let before = &ws.cumulative[i];
                    let after = &ws.cumulative[i + 1];
                    // The point in the frame the unit acts on: x = before(T_i(y)).
                    let y = after.r.transpose() * (xk - after.t);
                    let qi = q[i];
                    let tangent = Matrix3::identity() - u.axis * u.axis.transpose();
                    let (d_axis, d_point) = match u.kind {
                        UnitKind::Revolute => {
                            let v = y - u.point;
                            let (s, c) = qi.sin_cos();
                            let w = u.axis;
                            let dw = -v.cross_matrix() * s
                                + (Matrix3::identity() * w.dot(&v) + w * v.transpose()) * (1.0 - c);
                            let dp = Matrix3::identity() - ws.unit_rotation[i];
                            (before.r * dw * tangent, Some(before.r * dp))
                        }
                        UnitKind::Prismatic => (before.r * tangent * qi, None),
                    };
                    for r in 0..3 {
                        for c in 0..3 {
                            dparams[row(r) + col + c] = d_axis[(r, c)];
                        }
                        if let Some(dp) = &d_point {
                            for c in 0..3 {
                                dparams[row(r) + col + 3 + c] = dp[(r, c)];
                            }
                        }
                    }
                }
                col += width;
            }
            let carried = ws.cumulative[e.moved_by].r;
            for r in 0..3 {
                for c in 0..3 {
                    dparams[row(r) + eff_offset + 3 * k + c] = carried[(r, c)];
                }
            }
        }
    }

    /// The learnt numbers as one vector: per joint its axis (and point), then effector points.
    pub fn params(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(self.n_params());
        self.write_params(&mut v);
        v
    }

    /// [`ChainSchema::params`] into `v` (cleared first; no allocation once it has the room).
    pub fn write_params(&self, v: &mut Vec<f64>) {
        v.clear();
        for u in &self.joints {
            v.extend_from_slice(u.axis.as_slice());
            if u.kind == UnitKind::Revolute {
                v.extend_from_slice(u.point.as_slice());
            }
        }
        for e in &self.effectors {
            v.extend_from_slice(e.point.as_slice());
        }
    }

    /// Set the learnt numbers from [`ChainSchema::params`] order, normalising the axes and
    /// keeping each rotation's point where its axis line passes nearest the base origin (a point
    /// slides freely along its axis; left free, fits drift it hundreds of metres away, which
    /// makes the axis's own derivative huge).
    pub fn set_params(&mut self, v: &[f64]) {
        debug_assert_eq!(v.len(), self.n_params());
        let mut at = 0;
        let take = |at: &mut usize| {
            let p = Vector3::new(v[*at], v[*at + 1], v[*at + 2]);
            *at += 3;
            p
        };
        for u in &mut self.joints {
            let a = take(&mut at);
            let n = a.norm();
            if n > 0.0 {
                u.axis = a / n;
            }
            if u.kind == UnitKind::Revolute {
                let p = take(&mut at);
                u.point = p - u.axis * p.dot(&u.axis);
            }
        }
        for e in &mut self.effectors {
            e.point = take(&mut at);
        }
    }

    /// Moments of the axis lines about the base origin: `p × w`. The line is what a rotation
    /// unit means; its point can slide along it without changing the schema.
    pub fn axis_moment(&self, i: usize) -> Vector3<f64> {
        let u = &self.joints[i];
        u.point.cross(&u.axis)
    }
}
