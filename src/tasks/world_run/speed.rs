//! Where a world's wall time goes: settling, looking, and reaches followed by the camera.

use std::time::Instant;

use super::goals;
use crate::body::Body;
use crate::error::{Error, Result};
use crate::kinematics::Chain;
use crate::world::{Referee, Settle, World, move_to};

/// Where a world's wall time goes: babbled looks split into settling (the physics) and the
/// look (the frame and the detector), and reaches followed with the camera looking at a fixed
/// rate of simulated time during the motion.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct WorldSpeed {
    /// Looks babbled.
    pub looks: usize,
    /// Simulated time settling per look (s).
    pub settle_sim_s: f64,
    /// Wall time settling per look (ms).
    pub settle_wall_ms: f64,
    /// Wall time of one look (ms).
    pub look_wall_ms: f64,
    /// Reaches followed.
    pub reaches: usize,
    /// The camera's rate during them (Hz of simulated time).
    pub camera_hz: f64,
    /// Simulated time of the reaches (s).
    pub follow_sim_s: f64,
    /// Wall time of the reaches (s).
    pub follow_wall_s: f64,
    /// Frames taken during them.
    pub follow_frames: usize,
}

/// Measure [`WorldSpeed`]: `looks` babbled postures (seeded), then `reaches` motions of the
/// description to goals as [`run`](super::run) draws them, played through the servos while the camera
/// looks every `1 / camera_hz` s of simulated time.
pub fn speed<W: World + Referee + ?Sized>(
    world: &mut W,
    nominal: &Chain,
    looks: usize,
    reaches: usize,
    camera_hz: f64,
    seed: u64,
    settle: &Settle,
) -> Result<WorldSpeed> {
    if looks == 0 || looks > 1_000_000 || reaches > 1_000_000 {
        return Err(Error::Invalid(format!(
            "speed: {looks} looks and {reaches} reaches: give 1 to 1,000,000 looks"
        )));
    }
    if !(camera_hz.is_finite() && camera_hz > 0.0 && camera_hz <= 1e4) {
        return Err(Error::Invalid(format!(
            "speed: a camera at {camera_hz} Hz: give (0, 10000]"
        )));
    }
    world.reset()?;
    let postures = crate::babble::babble(
        nominal,
        &crate::babble::BabbleParams {
            samples: looks,
            seed,
            ..crate::babble::BabbleParams::default()
        },
    )?;
    let mut q = vec![0.0; nominal.dof()];
    let (mut sim, mut settle_wall, mut look_wall) = (0.0, 0.0, 0.0);
    for target in postures.q.chunks_exact(nominal.dof()) {
        let t = Instant::now();
        sim += move_to(world, target, settle, &mut q)?;
        settle_wall += t.elapsed().as_secs_f64();
        let t = Instant::now();
        world.look()?;
        look_wall += t.elapsed().as_secs_f64();
    }
    let points: Vec<&str> = nominal.point_names().collect();
    let body = Body::of_chain(nominal).points(&points).exact().build()?;
    let limits = body.limits();
    let period = 1.0 / camera_hz;
    let (mut frames, t, sim0) = (0, Instant::now(), world.time());
    for goal in goals(nominal, reaches, seed)? {
        world.encoders(&mut q)?;
        for (v, (lo, hi)) in q.iter_mut().zip(&limits) {
            *v = v.clamp(*lo, *hi);
        }
        let (_, motion) = body.motion_from(goal, &q, 50.0)?;
        // Each sample commanded at its time, a frame at every camera tick between.
        let start = world.time();
        let mut next_frame = start;
        for i in 0..motion.len() {
            let at = start + motion.t_s[i];
            while next_frame < at {
                world.advance(next_frame - world.time())?;
                world.look()?;
                frames += 1;
                next_frame += period;
            }
            world.advance(at - world.time())?;
            world.command(motion.q_at(i))?;
        }
    }
    Ok(WorldSpeed {
        looks,
        settle_sim_s: sim / looks as f64,
        settle_wall_ms: settle_wall / looks as f64 * 1e3,
        look_wall_ms: look_wall / looks as f64 * 1e3,
        reaches,
        camera_hz,
        follow_sim_s: world.time() - sim0,
        follow_wall_s: t.elapsed().as_secs_f64(),
        follow_frames: frames,
    })
}
