//! Force fields (SPEC §3–4): attractors in effector space and the joint-space field.

use nalgebra::{Cholesky, Matrix3, Vector3};

use super::network::PmpNetwork;
use super::path::VirtualPath;
use crate::error::{Error, Result};

/// Virtual stiffness of an attractor (per mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stiffness {
    /// The same stiffness along every axis.
    Isotropic(f64),
    /// A symmetric positive-definite 3×3 matrix: shapes the path (a stiff axis converges first).
    Matrix(Matrix3<f64>),
}

impl Stiffness {
    /// The 3×3 stiffness matrix K.
    pub fn matrix(&self) -> Matrix3<f64> {
        match self {
            Stiffness::Isotropic(k) => Matrix3::identity() * *k,
            Stiffness::Matrix(m) => *m,
        }
    }
}

/// The farthest a target may lie from the root (mm): 100 m, beyond any robot this serves.
pub const MAX_TARGET_MM: f64 = 1e5;

/// `F = K (x_T − x)` on one point of the network.
#[derive(Debug, Clone, PartialEq)]
pub struct Attractor {
    /// Index of the pulled point among the network's points.
    pub point: usize,
    /// The goal x_T (mm, root frame).
    pub target: Vector3<f64>,
    /// The stiffness K, kept with its lower Cholesky factor L (K = L Lᵀ, the relaxation works
    /// with Lᵀ J): set both through [`Attractor::new`] or [`Attractor::with_stiffness`].
    stiffness: Matrix3<f64>,
    pub(crate) chol: Matrix3<f64>,
    /// The virtual trajectory the target follows from the point's start (default: straight).
    pub path: Option<VirtualPath>,
    /// Whether the verdict waits for this point (default). An attractor that only shapes the
    /// posture (a wrist above the tool tip for the approach direction) does not: a learnt body's
    /// small error in the wrist–tip distance must not turn a reached goal into "out of reach".
    pub judged: bool,
}

impl Attractor {
    /// An attractor pulling the network's point `point` (by name) to `target` (mm).
    pub fn new(
        net: &PmpNetwork,
        point: &str,
        target: [f64; 3],
        stiffness: Stiffness,
    ) -> Result<Attractor> {
        let idx = net.point_index(point)?;
        if let Some(v) = target
            .iter()
            .find(|v| !(v.is_finite() && v.abs() <= MAX_TARGET_MM))
        {
            return Err(Error::Invalid(format!(
                "target for point '{point}': coordinate {v:e} mm is not a finite number within \
                 ±{MAX_TARGET_MM:e} mm"
            )));
        }
        let (stiffness, chol) = factor(stiffness, point)?;
        Ok(Attractor {
            point: idx,
            target: Vector3::from(target),
            stiffness,
            chol,
            path: None,
            judged: true,
        })
    }

    /// The stiffness K (N/mm in the paper's units: a force per mm of the point's miss).
    pub fn stiffness(&self) -> &Matrix3<f64> {
        &self.stiffness
    }

    /// The attractor with another stiffness (checked as in [`Attractor::new`]).
    pub fn with_stiffness(mut self, net: &PmpNetwork, stiffness: Stiffness) -> Result<Attractor> {
        let name = net.points.get(self.point).map_or("?", String::as_str);
        (self.stiffness, self.chol) = factor(stiffness, name)?;
        Ok(self)
    }

    /// The attractor as a shaping one: it pulls, but the verdict does not wait for its point.
    pub fn shaping(mut self) -> Attractor {
        self.judged = false;
        self
    }

    /// The attractor with its virtual target moving along `path` (checked) instead of straight.
    pub fn along(mut self, path: VirtualPath) -> Result<Attractor> {
        path.validate()?;
        self.path = Some(path);
        Ok(self)
    }
}

/// K and its lower Cholesky factor, refused unless symmetric positive definite.
fn factor(stiffness: Stiffness, point: &str) -> Result<(Matrix3<f64>, Matrix3<f64>)> {
    let k = stiffness.matrix();
    let sym = (k - k.transpose()).abs().max() <= 1e-12 * k.abs().max().max(1e-300);
    let chol = Cholesky::new(k).filter(|_| sym && k.iter().all(|v| v.is_finite()));
    let Some(chol) = chol else {
        return Err(Error::Invalid(format!(
            "stiffness of the attractor on '{point}' must be symmetric positive definite; got {k}"
        )));
    };
    Ok((k, chol.l()))
}

/// The joint-space field: a repulsion from the limits and, optionally, an attraction toward a
/// rest posture (to keep away from strain). Gains are fractions per unit of time-base progress:
/// the field moves a joint by `gain · min(Δu, 1) · A_i/A_max` of its distance to where the field
/// wants it. It shapes the path; in the final equilibrium phase it is off, so the goal decides the
/// end point. The limits themselves are hard stops in the integrator, never crossed.
#[derive(Debug, Clone, PartialEq)]
pub struct JointField {
    /// Width of the repulsive band at each limit, as a fraction of the joint's range.
    pub limit_margin: f64,
    /// Gain of the repulsion from the limits, in [0, 1].
    pub limit_gain: f64,
    /// An attraction toward a rest posture; `None`: no rest posture.
    pub rest: Option<RestPosture>,
}

/// A posture the joint field attracts the body toward, away from strain.
#[derive(Debug, Clone, PartialEq)]
pub struct RestPosture {
    /// The rest posture (one value per network joint, rad).
    pub posture: Vec<f64>,
    /// Gain of the attraction toward it, in [0, 1].
    pub gain: f64,
}

impl Default for JointField {
    fn default() -> Self {
        JointField {
            limit_margin: 0.05,
            limit_gain: 0.5,
            rest: None,
        }
    }
}

impl JointField {
    /// Refuses a margin outside [0, 0.5), a gain outside [0, 1] or a rest posture that does not fit
    /// `net`.
    pub fn validate(&self, net: &PmpNetwork) -> Result<()> {
        if !(0.0..0.5).contains(&self.limit_margin) {
            return Err(Error::Invalid(format!(
                "joint field: limit_margin = {} must lie in [0, 0.5) (fraction of each range)",
                crate::io::shown(self.limit_margin)
            )));
        }
        if !(0.0..=1.0).contains(&self.limit_gain) {
            return Err(Error::Invalid(format!(
                "joint field: limit_gain = {} must lie in [0, 1]",
                crate::io::shown(self.limit_gain)
            )));
        }
        if let Some(r) = &self.rest {
            if !(0.0..=1.0).contains(&r.gain) {
                return Err(Error::Invalid(format!(
                    "joint field: rest gain = {} must lie in [0, 1]",
                    crate::io::shown(r.gain)
                )));
            }
            net.check_posture(&r.posture)
                .map_err(|e| Error::Invalid(format!("joint field: rest posture: {e}")))?;
        }
        Ok(())
    }
}

/// Every field acting in one relaxation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Fields {
    /// The attractors in effector (or tool) space: the goals.
    pub attractors: Vec<Attractor>,
    /// The joint-space field.
    pub joint: JointField,
}

impl Fields {
    /// One attractor of unit isotropic stiffness pulling `net`'s point `point` to `target` (mm),
    /// and the default joint field: a plain reach.
    pub fn one_attractor(net: &PmpNetwork, point: &str, target: [f64; 3]) -> Result<Fields> {
        Ok(Fields {
            attractors: vec![Attractor::new(
                net,
                point,
                target,
                Stiffness::Isotropic(1.0),
            )?],
            joint: JointField::default(),
        })
    }
}
