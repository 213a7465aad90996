//! A prior from the robot's description: a real robot differs from its description by no more
//! than its manufacturing and assembly tolerances, which its user knows (joint origins within a
//! few mm and a fraction of a degree, encoder zeros within a fraction of a degree).
//!
//! The tolerances are 1σ of Gaussian deviations per joint: the encoder's zero offset, the joint
//! origin's translation (per axis) and its rotation (per axis). Their effect on the chain
//! schema's numbers is the Jacobian of the schema of the deviated description with respect to
//! them, so the prior lives on the schema's identifiable joint numbers (4 per rotation, 2 per
//! translation, as in [`super::uncertainty`]) as N(description, A Σ Aᵀ). Two things the
//! description does not fix stay free: the rigid motion between the camera's frame and the
//! description's base (profiled out: the prior judges the schema after the rigid motion that
//! brings it closest to the description), and the effector points (an unknown tool or marker),
//! on which it says nothing.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Rotation3, SymmetricEigen, Translation3};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::chain::{ChainSchema, EffectorUnit, JointUnit, UnitKind};
use crate::error::{Error, Result};
use crate::kinematics::{Chain, JointKind};

/// How far the real robot may be from its description, 1σ per joint (what its user states).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tolerance {
    /// A rotating joint's encoder zero offset (deg).
    pub zero_offset_deg: f64,
    /// A sliding joint's encoder zero offset (mm).
    #[serde(default)]
    pub zero_offset_mm: f64,
    /// A joint origin's translation, per axis (mm).
    pub origin_mm: f64,
    /// A joint origin's rotation, per axis (deg).
    pub origin_deg: f64,
}

impl Tolerance {
    /// The tolerance's fields with their names, for errors.
    pub fn fields(&self) -> [(&'static str, f64); 4] {
        [
            ("zero_offset_deg", self.zero_offset_deg),
            ("zero_offset_mm", self.zero_offset_mm),
            ("origin_mm", self.origin_mm),
            ("origin_deg", self.origin_deg),
        ]
    }

    /// Every field a finite number in [0, 1000], not all zero (an exact description is no
    /// prior but a constraint).
    pub fn validate(&self) -> Result<()> {
        for (name, v) in self.fields() {
            if !(v.is_finite() && (0.0..=1000.0).contains(&v)) {
                return Err(Error::Invalid(format!(
                    "prior tolerance {name} = {} is not a number in [0, 1000]",
                    crate::io::shown(v)
                )));
            }
        }
        if self.fields().iter().all(|(_, v)| *v == 0.0) {
            return Err(Error::Invalid(
                "prior tolerance: every field is 0; give the description's tolerances (a zero \
                 tolerance claims an exact robot)"
                    .into(),
            ));
        }
        Ok(())
    }

    /// Every field times `k` (a mis-stated tolerance).
    pub fn scaled(&self, k: f64) -> Tolerance {
        Tolerance {
            zero_offset_deg: self.zero_offset_deg * k,
            zero_offset_mm: self.zero_offset_mm * k,
            origin_mm: self.origin_mm * k,
            origin_deg: self.origin_deg * k,
        }
    }
}

/// The prior of a chain schema from its description and tolerances. Immutable once built.
#[derive(Debug, Clone)]
pub struct DescriptionPrior {
    description: ChainSchema,
    /// Two unit vectors across each description axis: the directions the prior's numbers are
    /// measured along.
    across: Vec<[Vector3<f64>; 2]>,
    /// C^(-1/2) over the prior's numbers: the prior's residual is this times their deviation.
    root: DMatrix<f64>,
    tolerance: Tolerance,
}

/// The rigid motion `v ↦ R(ω) v + t` of six numbers (ω, t).
fn rigid(h: &[f64; 6]) -> (Matrix3<f64>, Vector3<f64>) {
    let r = Rotation3::new(Vector3::new(h[0], h[1], h[2])).into_inner();
    (r, Vector3::new(h[3], h[4], h[5]))
}

/// A schema moved rigidly: axes turned by `r`, points by `r` and shifted by `t`.
pub fn moved(s: &ChainSchema, r: &Matrix3<f64>, t: &Vector3<f64>) -> ChainSchema {
    let joints = s
        .joints
        .iter()
        .map(|u| {
            let axis = r * u.axis;
            let point = match u.kind {
                UnitKind::Revolute => {
                    let p = r * u.point + t;
                    p - axis * p.dot(&axis)
                }
                UnitKind::Prismatic => Vector3::zeros(),
            };
            JointUnit {
                kind: u.kind,
                axis,
                point,
            }
        })
        .collect();
    let effectors = s
        .effectors
        .iter()
        .map(|e| EffectorUnit {
            point: r * e.point + t,
            moved_by: e.moved_by,
        })
        .collect();
    ChainSchema { joints, effectors }
}

impl DescriptionPrior {
    /// The prior of `chain`'s schema within `tolerance` of it.
    pub fn new(chain: &Chain, tolerance: &Tolerance) -> Result<DescriptionPrior> {
        tolerance.validate()?;
        let description = ChainSchema::of_chain(chain)?;
        let across = description
            .joints
            .iter()
            .map(|u| super::uncertainty::across_axis(&u.axis))
            .collect();
        let mut prior = DescriptionPrior {
            description,
            across,
            root: DMatrix::zeros(0, 0),
            tolerance: *tolerance,
        };
        let k = prior.numbers();
        // Columns: each deviation's effect on the prior's numbers, times its σ.
        let columns = prior.deviation_columns(chain)?;
        let a = DMatrix::from_columns(&columns);
        let c = &a * a.transpose();
        let eig = SymmetricEigen::new(c);
        let top = eig.eigenvalues.iter().copied().fold(0.0, f64::max);
        if top.is_nan() || top <= 0.0 {
            return Err(Error::Invalid(
                "prior: the tolerances move none of the schema's numbers".into(),
            ));
        }
        // A direction no deviation moves is held a millionth of the loosest one's spread.
        let floor = top * 1e-12;
        let mut root = DMatrix::zeros(k, k);
        for (i, &l) in eig.eigenvalues.iter().enumerate() {
            let v = eig.eigenvectors.column(i);
            root += v * v.transpose() / l.max(floor).sqrt();
        }
        prior.root = root;
        Ok(prior)
    }

    /// The tolerance the prior was built from.
    pub fn tolerance(&self) -> &Tolerance {
        &self.tolerance
    }

    /// The description's schema.
    pub fn description(&self) -> &ChainSchema {
        &self.description
    }

    /// The prior's numbers: 4 per rotating joint, 2 per sliding one.
    pub fn numbers(&self) -> usize {
        self.description
            .joints
            .iter()
            .map(|u| match u.kind {
                UnitKind::Revolute => 4,
                UnitKind::Prismatic => 2,
            })
            .sum()
    }

    /// The effect of each deviation (1σ) on the prior's numbers, by central differences on the
    /// description with that joint's origin moved.
    fn deviation_columns(&self, chain: &Chain) -> Result<Vec<DVector<f64>>> {
        let model = chain.model();
        let joints: Vec<&str> = chain.joint_names().collect();
        let points: Vec<&str> = chain.point_names().collect();
        let tol = &self.tolerance;
        let eps = 1e-6;
        let mut out = Vec::new();
        for &j in chain.joint_indices() {
            let joint = &model.joints[j];
            let axis = joint.axis.into_inner();
            let mut parts: Vec<(Isometry3<f64>, f64)> = Vec::new();
            match joint.kind {
                JointKind::Prismatic => parts.push((
                    Isometry3::from_parts(Translation3::from(axis), UnitQuaternion::identity()),
                    tol.zero_offset_mm * 1e-3,
                )),
                JointKind::Revolute | JointKind::Continuous => parts.push((
                    Isometry3::from_parts(
                        Translation3::identity(),
                        UnitQuaternion::from_scaled_axis(axis),
                    ),
                    tol.zero_offset_deg.to_radians(),
                )),
            }
            for k in 0..3 {
                let e = Vector3::ith(k, 1.0);
                parts.push((
                    Isometry3::from_parts(Translation3::from(e), UnitQuaternion::identity()),
                    tol.origin_mm * 1e-3,
                ));
                parts.push((
                    Isometry3::from_parts(
                        Translation3::identity(),
                        UnitQuaternion::from_scaled_axis(e),
                    ),
                    tol.origin_deg.to_radians(),
                ));
            }
            for (unit, sigma) in parts {
                if sigma == 0.0 {
                    continue;
                }
                let mut z = [Vec::new(), Vec::new()];
                for (side, sign) in [(0, 1.0), (1, -1.0)] {
                    let step = Isometry3::from_parts(
                        Translation3::from(unit.translation.vector * (sign * eps)),
                        UnitQuaternion::from_scaled_axis(
                            unit.rotation.scaled_axis() * (sign * eps),
                        ),
                    );
                    let mut m = (**model).clone();
                    m.joints[j].origin *= step;
                    let c = Chain::new(Arc::new(m), chain.name(), &joints, &points)?;
                    z[side] = self.deviation(&ChainSchema::of_chain(&c)?.params(), &[0.0; 6]);
                }
                out.push(DVector::from_fn(z[0].len(), |i, _| {
                    (z[0][i] - z[1][i]) / (2.0 * eps) * sigma
                }));
            }
        }
        Ok(out)
    }

    /// The prior's numbers of a schema's numbers `params` moved rigidly by `h`: each axis's
    /// turn across the description's, and each rotation axis's offset across it (measured
    /// square to the schema's axis, so a point sliding along its axis changes nothing).
    fn deviation(&self, params: &[f64], h: &[f64; 6]) -> Vec<f64> {
        let (r, t) = rigid(h);
        let mut z = Vec::with_capacity(self.numbers());
        let mut at = 0;
        for (u, [a, b]) in self.description.joints.iter().zip(&self.across) {
            let w = Vector3::new(params[at], params[at + 1], params[at + 2]);
            let w = r * (w / w.norm().max(1e-300));
            z.push(a.dot(&w));
            z.push(b.dot(&w));
            at += 3;
            if u.kind == UnitKind::Revolute {
                let p = r * Vector3::new(params[at], params[at + 1], params[at + 2]) + t;
                let d = p - u.point;
                let d = d - w * w.dot(&d);
                z.push(a.dot(&d));
                z.push(b.dot(&d));
                at += 3;
            }
        }
        z
    }

    /// The prior's residual C^(-1/2)·z of `params` moved by `h`.
    fn residual(&self, params: &[f64], h: &[f64; 6]) -> DVector<f64> {
        &self.root * DVector::from_vec(self.deviation(params, h))
    }

    /// The Jacobian of the residual with respect to `h` (central differences).
    fn rigid_jacobian(&self, params: &[f64], h: &[f64; 6]) -> DMatrix<f64> {
        let eps = 1e-7;
        let cols: Vec<DVector<f64>> = (0..6)
            .map(|i| {
                let (mut up, mut down) = (*h, *h);
                up[i] += eps;
                down[i] -= eps;
                (self.residual(params, &up) - self.residual(params, &down)) / (2.0 * eps)
            })
            .collect();
        DMatrix::from_columns(&cols)
    }

    /// Brings `h` to the rigid motion that takes `params` closest to the description (Gauss–
    /// Newton from the `h` given); the prior's cost ½|r|² there.
    pub(crate) fn align(&self, params: &[f64], h: &mut [f64; 6]) -> f64 {
        for _ in 0..20 {
            let r = self.residual(params, h);
            let j = self.rigid_jacobian(params, h);
            let Some(step) = (j.transpose() * &j)
                .cholesky()
                .map(|c| c.solve(&(-j.transpose() * r)))
            else {
                break;
            };
            for (hi, si) in h.iter_mut().zip(step.iter()) {
                *hi += si;
            }
            if step.norm() < 1e-13 {
                break;
            }
        }
        0.5 * self.residual(params, h).norm_squared()
    }

    /// The prior's Gauss–Newton information and gradient over the schema's numbers at `s`, with
    /// the rigid motion profiled out, and its cost (1/σ² units: add σ²× them to a fit's normal
    /// equations). `h` is the rigid motion, refined here.
    pub(crate) fn normal_equations(
        &self,
        s: &ChainSchema,
        h: &mut [f64; 6],
    ) -> (DMatrix<f64>, DVector<f64>, f64) {
        let params = s.params();
        let cost = self.align(&params, h);
        let r = self.residual(&params, h);
        let k = r.len();
        let np = params.len();
        let eps = 1e-7;
        let mut jt = DMatrix::zeros(k, np);
        // The effector points come last and the prior says nothing of them.
        let joint_numbers: usize = s.joints.iter().map(|u| u.kind.n_params()).sum();
        for c in 0..joint_numbers {
            let (mut up, mut down) = (params.clone(), params.clone());
            up[c] += eps;
            down[c] -= eps;
            let d = (self.residual(&up, h) - self.residual(&down, h)) / (2.0 * eps);
            jt.set_column(c, &d);
        }
        let jh = self.rigid_jacobian(&params, h);
        let projected = match (jh.transpose() * &jh).try_inverse() {
            Some(inv) => &jt - &jh * (inv * (jh.transpose() * &jt)),
            None => jt.clone(),
        };
        // Jθᵀ P⊥ Jθ = (P⊥Jθ)ᵀ(P⊥Jθ), P⊥ the projection off the rigid motions.
        let info = projected.transpose() * &projected;
        let grad = projected.transpose() * &r;
        (info, grad, cost)
    }

    /// The prior's information over the schema's numbers at `s` (1/σ² units: m⁻², rad⁻²).
    pub fn information(&self, s: &ChainSchema) -> Result<DMatrix<f64>> {
        self.check_shape(s)?;
        Ok(self.normal_equations(s, &mut [0.0; 6]).0)
    }

    /// The prior's cost ½|r|² of `s` after the best rigid motion.
    pub fn cost(&self, s: &ChainSchema) -> Result<f64> {
        self.check_shape(s)?;
        Ok(self.align(&s.params(), &mut [0.0; 6]))
    }

    /// Whether `s` has the description's joints (kinds, order) and points.
    pub fn check_shape(&self, s: &ChainSchema) -> Result<()> {
        let shape = super::chain_fit::ChainShape::of;
        if shape(s) != shape(&self.description) {
            return Err(Error::Invalid(
                "prior: the schema's joints or points are not its description's".into(),
            ));
        }
        Ok(())
    }
}

/// The rigid motion (R, t) that best takes the points `from` onto `to` (both `points × 3`,
/// row-major) in least squares (Kabsch 1976), the outliers beyond 3× the median distance left
/// out of a second pass.
pub fn best_rigid(from: &[f64], to: &[f64]) -> (Matrix3<f64>, Vector3<f64>) {
    let pts = |v: &[f64]| -> Vec<Vector3<f64>> {
        v.chunks_exact(3)
            .map(|c| Vector3::new(c[0], c[1], c[2]))
            .collect()
    };
    let (a, b) = (pts(from), pts(to));
    let solve = |keep: &[bool]| -> (Matrix3<f64>, Vector3<f64>) {
        let n = keep.iter().filter(|k| **k).count().max(1) as f64;
        let sum = |v: &[Vector3<f64>]| {
            v.iter()
                .zip(keep)
                .filter(|(_, k)| **k)
                .fold(Vector3::zeros(), |s, (p, _)| s + p)
                / n
        };
        let (ca, cb) = (sum(&a), sum(&b));
        let mut m = Matrix3::zeros();
        for ((p, q), k) in a.iter().zip(&b).zip(keep) {
            if *k {
                m += (q - cb) * (p - ca).transpose();
            }
        }
        let svd = m.svd(true, true);
        let (u, vt) = (
            svd.u.unwrap_or_else(Matrix3::identity),
            svd.v_t.unwrap_or_else(Matrix3::identity),
        );
        let d = (u * vt).determinant().signum();
        let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt;
        (r, cb - r * ca)
    };
    let all = vec![true; a.len()];
    let (r, t) = solve(&all);
    let dist: Vec<f64> = a
        .iter()
        .zip(&b)
        .map(|(p, q)| (r * p + t - q).norm())
        .collect();
    let mut sorted = dist.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
    let keep: Vec<bool> = dist.iter().map(|d| *d <= 3.0 * median + 1e-12).collect();
    solve(&keep)
}
