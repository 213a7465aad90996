//! The world the body computes itself: the real body is its description with deviations
//! ([`RealBody`]), the servos reach their command at once, and the camera errs on exact
//! positions ([`Camera`]: its pose, noise, wrong detections, dropped markers).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::{Look, Referee, World};
use crate::error::Result;
use crate::observe::camera::{Camera, Sighting};
use crate::observe::real::{RealBody, RealWorkspace};

/// A [`World`] computed from a real body and a camera.
#[derive(Debug, Clone)]
pub struct KinematicWorld {
    body: RealBody,
    camera: Camera,
    seed: u64,
    rng: ChaCha8Rng,
    joints: Vec<String>,
    markers: Vec<String>,
    start: Vec<f64>,
    reading: Vec<f64>,
    time: f64,
    ws: RealWorkspace,
    x: Vec<f64>,
}

impl KinematicWorld {
    /// The world of `body` seen by `camera`, starting at `start` (encoder readings); `seed`
    /// draws the camera's errors.
    pub fn new(body: RealBody, camera: Camera, start: Vec<f64>, seed: u64) -> Result<Self> {
        body.nominal.check_joints(&start)?;
        let joints = body.nominal.joint_names().map(String::from).collect();
        let markers: Vec<String> = body.nominal.point_names().map(String::from).collect();
        let ws = body.workspace();
        let x = vec![0.0; 3 * markers.len()];
        Ok(KinematicWorld {
            rng: ChaCha8Rng::seed_from_u64(seed ^ camera.seed.rotate_left(17) ^ 0x0b5e),
            seed,
            reading: start.clone(),
            start,
            body,
            camera,
            joints,
            markers,
            time: 0.0,
            ws,
            x,
        })
    }

    /// The real body, which a change (a tool, a bend, a slip) may be applied to.
    pub fn body_mut(&mut self) -> &mut RealBody {
        &mut self.body
    }
}

impl World for KinematicWorld {
    fn joints(&self) -> &[String] {
        &self.joints
    }

    fn markers(&self) -> &[String] {
        &self.markers
    }

    fn command(&mut self, target: &[f64]) -> Result<()> {
        self.body.nominal.check_joints(target)?;
        self.reading.copy_from_slice(target);
        Ok(())
    }

    fn advance(&mut self, seconds: f64) -> Result<()> {
        self.time += seconds.max(0.0);
        Ok(())
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn encoders(&mut self, q: &mut [f64]) -> Result<()> {
        q.copy_from_slice(&self.reading);
        Ok(())
    }

    fn look(&mut self) -> Result<Look> {
        self.body
            .positions(&mut self.ws, &self.reading, &mut self.x)?;
        let markers = self
            .x
            .chunks_exact(3)
            .map(|p| match self.camera.sight(&mut self.rng, p) {
                Sighting::Seen(s) | Sighting::Outlier(s) => Some(s),
                Sighting::Dropped => None,
            })
            .collect();
        Ok(Look { markers })
    }

    fn reset(&mut self) -> Result<()> {
        self.reading.copy_from_slice(&self.start);
        self.time = 0.0;
        self.rng = ChaCha8Rng::seed_from_u64(self.seed ^ self.camera.seed.rotate_left(17) ^ 0x0b5e);
        Ok(())
    }
}

impl Referee for KinematicWorld {
    fn true_markers(&mut self, x: &mut [f64]) -> Result<()> {
        self.body
            .positions(&mut self.ws, &self.reading, &mut self.x)?;
        for (out, p) in x.chunks_exact_mut(3).zip(self.x.chunks_exact(3)) {
            out.copy_from_slice(&self.camera.ideal(p));
        }
        Ok(())
    }

    fn true_joint_positions(&mut self, x: &mut [f64]) -> Result<bool> {
        self.body.joint_positions(&mut self.ws, &self.reading, x)?;
        for p in x.chunks_exact_mut(3) {
            let b = self.camera.ideal(p);
            p.copy_from_slice(&b);
        }
        Ok(true)
    }
}
