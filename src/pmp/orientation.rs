//! Orientation goals: which way a hand faces, as PMP fields.
//!
//! The orientation field acts on markers: points one lever away from the hand point along its
//! frame's axes (`r_palm+x`, `r_palm+y`, `r_palm+z`). A goal pulls each marker it constrains to
//! where the goal's orientation puts it. The markers' forces, carried to the joints by their
//! Jacobians, add up to a force and a torque on the hand: the rotational part of the Jacobian
//! enters through the lever arm, and nothing is inverted. Any body that knows the markers can
//! take a pose goal: the description (which [`crate::kinematics::Model::with_markers`] gives
//! them), or a schema learnt with them among its points.
//!
//! A full orientation pulls the x and y markers (z follows); one axis ("the gripper pointing
//! down") pulls that axis's marker alone and leaves the hand free to turn about it.

use nalgebra::{Matrix3, Rotation3, Unit, UnitQuaternion, Vector3};

use crate::error::{Error, Result};

pub use crate::kinematics::{AXES, marker_name, marker_names};

/// Which way a hand faces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Orientation {
    /// The hand frame's orientation in the root frame.
    Full(UnitQuaternion<f64>),
    /// One hand axis (0 x, 1 y, 2 z; `negative` takes its opposite) along `direction` (root
    /// frame), the hand free to turn about it.
    Axis {
        /// The hand axis: 0 x, 1 y, 2 z.
        axis: usize,
        /// Whether the axis's opposite is aligned instead.
        negative: bool,
        /// The unit direction (root frame) the axis is aligned with.
        direction: Unit<Vector3<f64>>,
    },
}

impl Orientation {
    /// From a quaternion `[w, x, y, z]`, which must be of unit length to within 1e-3 (then
    /// renormalised): a quaternion far from unit length is a mistake, not a rotation.
    pub fn quaternion(wxyz: [f64; 4]) -> Result<Orientation> {
        let n = wxyz.iter().map(|v| v * v).sum::<f64>().sqrt();
        if let Some(v) = wxyz.iter().find(|v| !v.is_finite()) {
            return Err(Error::Invalid(format!(
                "orientation quaternion {wxyz:?} (w, x, y, z): {v} is not a finite number; give \
                 a unit quaternion"
            )));
        }
        if n == 0.0 {
            return Err(Error::Invalid(format!(
                "orientation quaternion {wxyz:?} (w, x, y, z) has zero length and is no \
                 rotation; give a unit quaternion"
            )));
        }
        if (n - 1.0).abs() > 1e-3 {
            return Err(Error::Invalid(format!(
                "orientation quaternion {wxyz:?} (w, x, y, z): give a unit quaternion (its \
                 length is {n})"
            )));
        }
        let q = nalgebra::Quaternion::new(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
        Ok(Orientation::Full(UnitQuaternion::from_quaternion(q)))
    }

    /// From an axis and an angle (rad): a rotation of `angle` about `axis` (root frame).
    pub fn axis_angle(axis: [f64; 3], angle: f64) -> Result<Orientation> {
        let a = direction("orientation axis", axis)?;
        if !(angle.is_finite() && angle.abs() <= 4.0 * std::f64::consts::PI) {
            return Err(Error::Invalid(format!(
                "orientation angle {angle} rad: give a finite angle within ±4π"
            )));
        }
        Ok(Orientation::Full(UnitQuaternion::from_axis_angle(
            &a, angle,
        )))
    }

    /// One hand axis pointing along `toward` (root frame): `hand_axis` is `x`, `y`, `z`, `-x`,
    /// `-y` or `-z`.
    pub fn pointing(hand_axis: &str, toward: [f64; 3]) -> Result<Orientation> {
        let (negative, name) = match hand_axis.strip_prefix('-') {
            Some(n) => (true, n),
            None => (false, hand_axis.strip_prefix('+').unwrap_or(hand_axis)),
        };
        let axis = AXES.iter().position(|a| *a == name).ok_or_else(|| {
            Error::Invalid(format!(
                "hand axis '{hand_axis}': give x, y, z, -x, -y or -z (the hand frame's axes)"
            ))
        })?;
        Ok(Orientation::Axis {
            axis,
            negative,
            direction: direction("pointing direction", toward)?,
        })
    }

    /// From text, as the command line takes it: `q:W,X,Y,Z` (a unit quaternion),
    /// `aa:X,Y,Z:DEG` (an axis and an angle in degrees), or `AXIS:X,Y,Z` (the hand's `x`, `y`,
    /// `z`, `-x`, `-y` or `-z` axis pointing along X,Y,Z; e.g. `z:0,0,-1`, pointing down).
    pub fn parse(text: &str) -> Result<Orientation> {
        let bad = |why: &str| {
            Error::Invalid(format!(
                "orientation '{text}': {why} (give q:W,X,Y,Z, aa:X,Y,Z:DEG or AXIS:X,Y,Z with \
                 AXIS one of x, y, z, -x, -y, -z)"
            ))
        };
        let numbers = |s: &str, n: usize| -> Result<Vec<f64>> {
            let v: Vec<f64> = s
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|e| bad(&format!("'{s}': {e}")))?;
            if v.len() != n {
                return Err(bad(&format!(
                    "'{s}' has {} values where {n} are needed",
                    v.len()
                )));
            }
            Ok(v)
        };
        let parts: Vec<&str> = text.trim().split(':').collect();
        match parts.as_slice() {
            ["q", v] => {
                let v = numbers(v, 4)?;
                Orientation::quaternion([v[0], v[1], v[2], v[3]])
            }
            ["aa", axis, deg] => {
                let a = numbers(axis, 3)?;
                let d = numbers(deg, 1)?[0];
                Orientation::axis_angle([a[0], a[1], a[2]], d.to_radians())
            }
            ["aa", ..] => Err(bad("an axis-angle is aa:X,Y,Z:DEG")),
            ["q", ..] => Err(bad("a quaternion is q:W,X,Y,Z")),
            [axis, v] => {
                let d = numbers(v, 3)?;
                Orientation::pointing(axis, [d[0], d[1], d[2]])
            }
            _ => Err(bad("not one of the three forms")),
        }
    }

    /// The markers this orientation pulls (axis indices), and where each goes relative to the
    /// hand point, `lever` away (the lever's units).
    pub fn marker_offsets(&self, lever: f64) -> Vec<(usize, Vector3<f64>)> {
        self.marker_offsets_in(&MarkerFrame::ideal(lever))
    }

    /// [`Orientation::marker_offsets`] for markers held where `frame` says: the offsets a body
    /// with that marker geometry can take all at once, so a pose goal asks of a learnt body only
    /// what its own hand can give.
    pub fn marker_offsets_in(&self, frame: &MarkerFrame) -> Vec<(usize, Vector3<f64>)> {
        match self {
            Orientation::Full(q) => vec![
                (0, q * Vector3::new(frame.x, 0.0, 0.0)),
                (1, q * Vector3::new(frame.y[0], frame.y[1], 0.0)),
            ],
            Orientation::Axis {
                axis,
                negative,
                direction,
            } => {
                let len = [frame.x, frame.y[0].hypot(frame.y[1]), frame.z][*axis];
                let s = if *negative { -len } else { len };
                vec![(*axis, s * direction.into_inner())]
            }
        }
    }

    /// The angle (rad) between this orientation and the one that the hand point and its three
    /// markers show.
    pub fn error(&self, point: [f64; 3], markers: [[f64; 3]; 3]) -> f64 {
        let p = Vector3::from(point);
        let axis = |a: usize| Vector3::from(markers[a]) - p;
        match self {
            Orientation::Full(q) => {
                // The seen frame, made orthonormal from its x and y markers.
                let x = axis(0).normalize();
                let z = x.cross(&axis(1)).normalize();
                let y = z.cross(&x);
                let seen = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
                rotation_angle(&(q.to_rotation_matrix().inverse() * seen))
            }
            Orientation::Axis {
                axis: a,
                negative,
                direction,
            } => {
                let s = if *negative { -1.0 } else { 1.0 };
                let (u, v) = (s * axis(*a), direction.into_inner());
                u.cross(&v).norm().atan2(u.dot(&v))
            }
        }
    }
}

/// Where a body holds its hand's three markers, in the frame [`Orientation::error`] sees in them
/// (x along the x marker, z normal to the x and y markers; mm): the x marker's distance, the y
/// marker's (x, y) and the z marker's distance. The description's are `lever` along each axis;
/// a schema learnt from noisy looks holds them a little off, and a rigid chain holds them the
/// same at every posture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerFrame {
    /// The x marker's distance from the hand point (mm).
    pub x: f64,
    /// The y marker's coordinates along the frame's x and y (mm).
    pub y: [f64; 2],
    /// The z marker's distance from the hand point (mm).
    pub z: f64,
}

impl MarkerFrame {
    /// Markers `lever` (mm) along the hand's axes.
    pub fn ideal(lever: f64) -> MarkerFrame {
        MarkerFrame {
            x: lever,
            y: [0.0, lever],
            z: lever,
        }
    }

    /// The frame a hand point and its three markers (mm) show; `None` when the markers do not
    /// span a frame (coincident or in line with the hand point).
    pub fn seen(point: [f64; 3], markers: [[f64; 3]; 3]) -> Option<MarkerFrame> {
        let p = Vector3::from(point);
        let axis = |a: usize| Vector3::from(markers[a]) - p;
        let x = axis(0).try_normalize(1e-9)?;
        let z = x.cross(&axis(1)).try_normalize(1e-9)?;
        let y = z.cross(&x);
        let f = MarkerFrame {
            x: axis(0).norm(),
            y: [axis(1).dot(&x), axis(1).dot(&y)],
            z: axis(2).norm(),
        };
        (f.x > 0.0 && f.y[1] > 0.0 && f.z > 0.0).then_some(f)
    }
}

/// A rotation's angle, from its sine (the skew part) and cosine (the trace) together: exact to
/// rounding at any angle, where the arccosine of the trace alone loses half the digits near 0.
fn rotation_angle(r: &Rotation3<f64>) -> f64 {
    let m = r.matrix();
    let sin2 = Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    )
    .norm();
    let cos2 = m.trace() - 1.0;
    sin2.atan2(cos2)
}

fn direction(what: &str, v: [f64; 3]) -> Result<Unit<Vector3<f64>>> {
    let d = Vector3::from(v);
    let n = d.norm();
    if !(v.iter().all(|x| x.is_finite()) && n > 1e-9 && n <= 1e9) {
        return Err(Error::Invalid(format!(
            "{what} {v:?}: give a finite, non-zero direction"
        )));
    }
    Ok(Unit::new_normalize(d))
}
