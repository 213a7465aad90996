//! An observation model (SPEC §10): a camera whose pose in the robot's base frame is off by a
//! rotation and a translation, with per-axis noise, a share of wrong detections and dropped
//! frames. Positions it reports are in the camera's own frame, which the robot takes for its base.
//!
//! ```toml
//! seed = 1
//! rotation_deg = [1.2, -0.8, 1.4]  # the pose error: roll, pitch, yaw; or
//! angle_deg = 2.0                  #   a turn by this angle about a random axis
//! translation_mm = [12, -10, 11]   # the pose error's shift; or
//! distance_mm = 20.0               #   a shift of this length in a random direction
//! noise_mm = 2.0                   # Gaussian noise per axis (or [σx, σy, σz])
//! outliers = 0.01                  # share of wrong detections:
//! outlier_range_mm = 2000.0        #   uniform within ± this of the true point, per axis
//! dropped = 0.05                   # share of frames where the hand is not seen
//! ```

use std::path::Path;

use nalgebra::{Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Noise per axis: one σ for all, or one per axis (mm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum NoiseMm {
    /// One standard deviation for all three axes (mm).
    All(f64),
    /// One standard deviation per axis: σx, σy, σz (mm).
    PerAxis([f64; 3]),
}

/// A camera file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraFile {
    /// Seed of the random turn axis and shift direction, and of the frames' noise (default 0).
    #[serde(default)]
    pub seed: u64,
    /// Pose error as roll, pitch, yaw (deg, each in ±180); exclusive with `angle_deg`.
    #[serde(default)]
    pub rotation_deg: Option<[f64; 3]>,
    /// Pose error as a turn by this angle (deg, 0 to 180) about a seeded random axis.
    #[serde(default)]
    pub angle_deg: Option<f64>,
    /// Pose error's shift along x, y, z (mm); exclusive with `distance_mm`.
    #[serde(default)]
    pub translation_mm: Option<[f64; 3]>,
    /// Pose error's shift as this length (mm) in a seeded random direction.
    #[serde(default)]
    pub distance_mm: Option<f64>,
    /// Gaussian noise on every seen coordinate (mm; none by default).
    #[serde(default)]
    pub noise_mm: Option<NoiseMm>,
    /// Share of frames that are wrong detections, 0 to 1 (default 0).
    #[serde(default)]
    pub outliers: f64,
    /// Half-width of a wrong detection's uniform spread about the true point, per axis (mm; default
    /// 2000).
    #[serde(default)]
    pub outlier_range_mm: Option<f64>,
    /// Share of frames where the point is not seen, 0 to 0.99 (default 0).
    #[serde(default)]
    pub dropped: f64,
}

/// The camera: its pose error and how it errs.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Seen = `pose` applied to the true position, plus noise.
    pub pose: nalgebra::Isometry3<f64>,
    /// σ per axis (m).
    pub noise: [f64; 3],
    /// Probability that a frame is a wrong detection.
    pub outliers: f64,
    /// Half-width of a wrong detection's spread, per axis (m).
    pub outlier_range: f64,
    /// Probability that a frame is dropped.
    pub dropped: f64,
    /// The camera file's seed, mixed with the babbling seed to draw the frames' noise, wrong
    /// detections and drops.
    pub seed: u64,
}

/// What the camera made of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sighting {
    /// The point seen where the camera puts it, with its noise (m, camera frame).
    Seen([f64; 3]),
    /// A wrong detection.
    Outlier([f64; 3]),
    /// The point was not seen; the frame is lost.
    Dropped,
}

impl Camera {
    /// A perfect camera at its nominal pose.
    pub fn perfect() -> Camera {
        Camera {
            pose: nalgebra::Isometry3::identity(),
            noise: [0.0; 3],
            outliers: 0.0,
            outlier_range: 0.0,
            dropped: 0.0,
            seed: 0,
        }
    }

    /// Read and check a camera file (TOML, as in the module's example).
    pub fn load(path: &Path) -> Result<Camera> {
        let text = crate::io::read_text(path, crate::io::SETTINGS_LIMIT, "camera file")?;
        Camera::parse(&text, &path.display().to_string())
    }

    /// Parse and check the text of a camera file; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Camera> {
        let f: CameraFile =
            toml::from_str(text).map_err(|e| Error::Invalid(format!("{file}: {e}")))?;
        let bad = |field: &str, why: String| Error::Invalid(format!("{file}: {field} {why}"));
        let num = |field: &str, v: f64, lo: f64, hi: f64| -> Result<f64> {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(v)
            } else {
                Err(bad(
                    field,
                    format!("= {} is not in [{lo}, {hi}]", crate::io::shown(v)),
                ))
            }
        };
        let mut rng = ChaCha8Rng::seed_from_u64(f.seed ^ 0xca11_b8a7e);
        let mut direction = || loop {
            let v = Vector3::new(
                rng.sample::<f64, _>(StandardNormal),
                rng.sample::<f64, _>(StandardNormal),
                rng.sample::<f64, _>(StandardNormal),
            );
            if v.norm() > 1e-6 {
                return Unit::new_normalize(v);
            }
        };
        let rotation = match (f.rotation_deg, f.angle_deg) {
            (Some(_), Some(_)) => {
                return Err(bad("rotation_deg", "and angle_deg: give one".into()));
            }
            (Some(r), None) => {
                for v in r {
                    num("rotation_deg", v, -180.0, 180.0)?;
                }
                UnitQuaternion::from_euler_angles(
                    r[0].to_radians(),
                    r[1].to_radians(),
                    r[2].to_radians(),
                )
            }
            (None, Some(a)) => UnitQuaternion::from_axis_angle(
                &direction(),
                num("angle_deg", a, 0.0, 180.0)?.to_radians(),
            ),
            (None, None) => UnitQuaternion::identity(),
        };
        let shift = match (f.translation_mm, f.distance_mm) {
            (Some(_), Some(_)) => {
                return Err(bad("translation_mm", "and distance_mm: give one".into()));
            }
            (Some(t), None) => {
                for v in t {
                    num("translation_mm", v, -1e5, 1e5)?;
                }
                Vector3::from(t) * 1e-3
            }
            (None, Some(d)) => direction().into_inner() * num("distance_mm", d, 0.0, 1e5)? * 1e-3,
            (None, None) => Vector3::zeros(),
        };
        let noise = match f.noise_mm {
            None => [0.0; 3],
            Some(NoiseMm::All(s)) => [num("noise_mm", s, 0.0, 1e4)? * 1e-3; 3],
            Some(NoiseMm::PerAxis(s)) => {
                let mut out = [0.0; 3];
                for k in 0..3 {
                    out[k] = num("noise_mm", s[k], 0.0, 1e4)? * 1e-3;
                }
                out
            }
        };
        Ok(Camera {
            pose: nalgebra::Isometry3::from_parts(Translation3::from(shift), rotation),
            noise,
            outliers: num("outliers", f.outliers, 0.0, 1.0)?,
            outlier_range: num(
                "outlier_range_mm",
                f.outlier_range_mm.unwrap_or(2000.0),
                0.0,
                1e5,
            )? * 1e-3,
            dropped: num("dropped", f.dropped, 0.0, 0.99)?,
            seed: f.seed,
        })
    }

    /// The same pose with nothing else wrong: no noise, wrong detections or dropped frames
    /// (what scoring against the truth compares with).
    pub fn clean(&self) -> Camera {
        Camera {
            noise: [0.0; 3],
            outliers: 0.0,
            dropped: 0.0,
            ..self.clone()
        }
    }

    /// Where a perfect camera at this pose sees the true position `x` (m).
    pub fn ideal(&self, x: &[f64]) -> [f64; 3] {
        let p = self.pose * Point3::new(x[0], x[1], x[2]);
        [p.x, p.y, p.z]
    }

    /// One frame of the true position `x` (m).
    pub fn sight(&self, rng: &mut ChaCha8Rng, x: &[f64]) -> Sighting {
        if rng.random::<f64>() < self.dropped {
            return Sighting::Dropped;
        }
        let p = self.ideal(x);
        if rng.random::<f64>() < self.outliers {
            let mut o = p;
            for v in &mut o {
                *v += self.outlier_range * (2.0 * rng.random::<f64>() - 1.0);
            }
            return Sighting::Outlier(o);
        }
        let mut s = p;
        for (v, sd) in s.iter_mut().zip(self.noise) {
            *v += sd * rng.sample::<f64, _>(StandardNormal);
        }
        Sighting::Seen(s)
    }
}
