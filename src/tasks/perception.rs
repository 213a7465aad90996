//! Simulated vision. An object at x is seen at x + b(x) + n: a bias b shared by nearby objects
//! (a constant offset plus a slow spatial gradient, as a miscalibrated stereo head gives) and
//! independent noise n, fresh at every look. The seen positions drive the controller; the true
//! positions judge it.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, UnitSphere};
use serde::{Deserialize, Serialize};

use super::geometry::P3;
use crate::error::{Error, Result};

/// Perception errors. Defaults: the acting reports' setting, a 15 mm shared bias and 2 mm noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerceptionParams {
    /// Size of the shared bias at the scene's centre (mm); its direction is drawn per trial.
    pub bias_mm: f64,
    /// How fast the bias changes across the scene (mm of bias per mm of distance): objects
    /// 100 mm apart are seen with biases about 100·gradient mm apart.
    pub bias_gradient: f64,
    /// Standard deviation of the independent noise per axis (mm).
    pub noise_mm: f64,
}

impl Default for PerceptionParams {
    fn default() -> Self {
        PerceptionParams {
            bias_mm: 15.0,
            bias_gradient: 0.01,
            noise_mm: 2.0,
        }
    }
}

impl PerceptionParams {
    /// Refuses negative or non-finite errors, values beyond [`MAX_MM`](super::geometry::MAX_MM) and
    /// a bias gradient of 0.5 mm/mm or more.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("bias_mm", self.bias_mm),
            ("bias_gradient", self.bias_gradient),
            ("noise_mm", self.noise_mm),
        ] {
            if !(super::geometry::in_scene(v) && v >= 0.0) {
                return Err(Error::Invalid(format!(
                    "perception {name} = {v:?}: must be ≥ 0 and at most {} mm",
                    super::geometry::MAX_MM
                )));
            }
        }
        if self.bias_gradient >= 0.5 {
            return Err(Error::Invalid(format!(
                "perception bias_gradient = {} is not a slow gradient (< 0.5 mm/mm)",
                self.bias_gradient
            )));
        }
        Ok(())
    }
}

/// One trial's eye: its bias field drawn once, its noise fresh at every look. Seeded.
pub struct Eye {
    offset: P3,
    gradient: [[f64; 3]; 3],
    center: P3,
    noise: [Normal<f64>; 3],
    rng: ChaCha8Rng,
}

impl Eye {
    /// An eye whose bias is `params.bias_mm` at `center` (mm).
    pub fn new(params: &PerceptionParams, center: P3, seed: u64) -> Result<Eye> {
        params.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let dir: [f64; 3] = UnitSphere.sample(&mut rng);
        let g = Normal::new(0.0, params.bias_gradient / 3f64.sqrt())
            .map_err(|e| Error::Invalid(format!("perception gradient: {e}")))?;
        let mut gradient = [[0.0; 3]; 3];
        for row in &mut gradient {
            for v in row.iter_mut() {
                *v = g.sample(&mut rng);
            }
        }
        let noise = Normal::new(0.0, params.noise_mm)
            .map_err(|e| Error::Invalid(format!("perception noise: {e}")))?;
        Ok(Eye {
            offset: dir.map(|d| d * params.bias_mm),
            gradient,
            center,
            noise: [noise; 3],
            rng,
        })
    }

    /// The eye of a camera whose pose in the robot's frame is off (one camera kept across
    /// trials, the frame a schema learnt from it lives in): seen = pose · x + noise, an affine
    /// bias `(R − I) x + t`. Its wrong detections and dropped frames are not simulated here:
    /// every look sees.
    pub fn of_camera(camera: &crate::observe::camera::Camera, seed: u64) -> Result<Eye> {
        let r = camera.pose.rotation.to_rotation_matrix();
        let t = camera.pose.translation.vector * 1e3;
        let mut gradient = [[0.0; 3]; 3];
        for (i, row) in gradient.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = r[(i, j)] - if i == j { 1.0 } else { 0.0 };
            }
        }
        let mut noise = [Normal::new(0.0, 0.0).expect("zero deviation"); 3];
        for (n, s) in noise.iter_mut().zip(camera.noise) {
            *n = Normal::new(0.0, s * 1e3)
                .map_err(|e| Error::Invalid(format!("camera noise {} mm: {e}", s * 1e3)))?;
        }
        Ok(Eye {
            offset: [t.x, t.y, t.z],
            gradient,
            center: [0.0; 3],
            noise,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// The bias at `x` (mm), without noise.
    pub fn bias(&self, x: P3) -> P3 {
        let d = [0, 1, 2].map(|k| x[k] - self.center[k]);
        [0, 1, 2].map(|r| {
            self.offset[r]
                + self.gradient[r][0] * d[0]
                + self.gradient[r][1] * d[1]
                + self.gradient[r][2] * d[2]
        })
    }

    /// One look at an object truly at `x`.
    pub fn see(&mut self, x: P3) -> P3 {
        let b = self.bias(x);
        [0, 1, 2].map(|k| x[k] + b[k] + self.noise[k].sample(&mut self.rng))
    }
}
