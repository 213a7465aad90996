//! The world the body computes itself: the real body is its description with deviations
//! ([`RealBody`]), the servos reach their command at once, and the camera errs on exact
//! positions ([`Camera`]: its pose, noise, wrong detections, dropped markers). With parts
//! ([`KinematicWorld::with_parts`]) it holds the assembly's fuse and box as
//! [`ComputedParts`].

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::mjcf::{FUSE, HOLE, Parts};
use super::parts::{ComputedParts, PartsSpec};
use super::{Look, PartsReferee, PartsWorld, Referee, Seating, Watch, World};
use crate::error::Result;
use crate::observe::camera::{Camera, Sighting};
use crate::observe::real_body::{RealBody, RealWorkspace};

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
    parts: Option<Box<ComputedParts>>,
    joint_x: Vec<f64>,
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
        let joint_x = vec![0.0; 3 * body.nominal.dof()];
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
            parts: None,
            joint_x,
        })
    }

    /// This world with the assembly's parts: the fuse and the box of `parts`, read as `spec`
    /// says; the camera looks for the fuse's knob and the box's fiducial after the body's
    /// points, the hand (the gripper) being the first of those.
    pub fn with_parts(mut self, parts: Parts, spec: PartsSpec) -> Result<Self> {
        if self.markers.is_empty() {
            return Err(crate::error::Error::Invalid(
                "a world with parts needs a hand: the chain has no point".into(),
            ));
        }
        self.parts = Some(Box::new(ComputedParts::new(parts, spec)?));
        self.markers.push(FUSE.into());
        self.markers.push(HOLE.into());
        self.x = vec![0.0; 3 * self.markers.len()];
        Ok(self)
    }

    /// The true points of the body (then the parts' markers) into `self.x`.
    fn true_points(&mut self) -> Result<()> {
        let n = 3 * self.body.nominal.point_names().count();
        self.body
            .positions(&mut self.ws, &self.reading, &mut self.x[..n])?;
        if let Some(p) = &self.parts {
            self.x[n..n + 3].copy_from_slice(&p.knob());
            self.x[n + 3..n + 6].copy_from_slice(&p.fiducial());
        }
        Ok(())
    }

    /// After a move: the held fuse follows the hand; the body's points and joints are watched
    /// against the table and the box.
    fn moved(&mut self) -> Result<()> {
        if self.parts.is_none() {
            return Ok(());
        }
        self.true_points()?;
        self.body
            .last_joint_positions(&self.ws, &mut self.joint_x)?;
        let n = 3 * self.body.nominal.point_names().count();
        let (joints, points, x) = (&self.joints, &self.markers, &self.x);
        let Some(p) = self.parts.as_deref_mut() else {
            return Ok(());
        };
        p.follow([x[0], x[1], x[2]]);
        let hit = match p.touching(&self.joint_x) {
            Some((k, what)) => Some((joints[k].clone(), what)),
            None => p
                .touching(&x[..n])
                .map(|(k, what)| (points[k].clone(), what)),
        };
        if let Some(h) = hit {
            p.count_contact(h);
        }
        Ok(())
    }

    fn parts_mut(&mut self) -> Result<&mut ComputedParts> {
        self.parts.as_deref_mut().ok_or_else(|| {
            crate::error::Error::Invalid(
                "this world has no parts (KinematicWorld::with_parts)".into(),
            )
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
        self.moved()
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
        self.true_points()?;
        let markers = self
            .x
            .chunks_exact(3)
            .map(|p| match self.camera.sight(&mut self.rng, p) {
                Sighting::Seen(s) | Sighting::Outlier(s) => Some(s),
                Sighting::Dropped => None,
            })
            .collect();
        Ok(Look {
            markers,
            noise: Vec::new(),
        })
    }

    fn reset(&mut self) -> Result<()> {
        self.reading.copy_from_slice(&self.start);
        self.time = 0.0;
        self.rng = ChaCha8Rng::seed_from_u64(self.seed ^ self.camera.seed.rotate_left(17) ^ 0x0b5e);
        if let Some(p) = self.parts.as_mut() {
            p.reset();
        }
        Ok(())
    }
}

impl Referee for KinematicWorld {
    fn true_markers(&mut self, x: &mut [f64]) -> Result<()> {
        self.true_points()?;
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

impl PartsWorld for KinematicWorld {
    fn place_parts(&mut self, fuse_xy: [f64; 2], box_xy: [f64; 2]) -> Result<()> {
        if !fuse_xy.iter().chain(&box_xy).all(|v| v.is_finite()) {
            return Err(crate::error::Error::Invalid(format!(
                "parts placed at {fuse_xy:?} and {box_xy:?}"
            )));
        }
        self.parts_mut()?.place(fuse_xy, box_xy);
        Ok(())
    }

    fn grip(&mut self, close: bool) -> Result<bool> {
        self.parts_mut()?;
        self.true_points()?;
        let hand = [self.x[0], self.x[1], self.x[2]];
        Ok(self.parts_mut()?.grip(close, hand))
    }
}

impl PartsReferee for KinematicWorld {
    fn seating(&mut self) -> Result<Seating> {
        Ok(self.parts_mut()?.seating())
    }

    fn reset_watch(&mut self) {
        if let Some(p) = self.parts.as_mut() {
            p.reset_watch();
        }
    }

    fn watch(&self) -> Watch {
        self.parts.as_ref().map(|p| p.watch()).unwrap_or_default()
    }
}
