//! Where the body acts and what it senses: a [`World`] takes joint targets, lets time pass, and
//! gives back what a robot gives, its joint encoders and what its camera sees of its markers.
//!
//! Two worlds implement it: [`kinematic::KinematicWorld`] (the real body as a deviated
//! description, a camera that errs on exact positions, servos that reach their command) and,
//! with the `mujoco` feature, [`mujoco::MujocoWorld`] (MuJoCo's dynamics, contact and rendered
//! camera frames, markers found in the pixels by [`detect`]). The loops here ([`babble`],
//! [`move_to`], [`follow`]) take any world and never ask which one it is.
//!
//! A world's ground truth is behind a second trait, [`Referee`], which only judges: the learner
//! and the controller are given encoders and sightings alone.

pub mod detect;
pub mod file;
pub mod kinematic;
pub mod mjcf;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod parts;

use crate::babble::{BabbleParams, babble as babble_postures};
use crate::error::{Error, Result};
use crate::kinematics::Chain;
use crate::observe::Observed;
use crate::observe::feasible::{LookCheck, View};

/// What the camera saw in one frame: per marker, its position (m, in the base frame the robot
/// takes the camera's stated pose to give), or `None` where it was hidden or out of view.
#[derive(Debug, Clone, PartialEq)]
pub struct Look {
    /// Per marker, in [`World::markers`] order.
    pub markers: Vec<Option<[f64; 3]>>,
    /// Per marker seen, its position's covariance (m², the same frame, row-major) where the
    /// camera's detector states one; empty where it does not.
    pub noise: Vec<Option<[f64; 9]>>,
}

impl Look {
    /// Whether every marker was seen.
    pub fn complete(&self) -> bool {
        self.markers.iter().all(Option::is_some)
    }

    /// Every marker's stated covariance, 9 values each in marker order, where the detector
    /// stated one for each.
    pub fn stated_noise(&self) -> Option<Vec<f64>> {
        (self.noise.len() == self.markers.len() && self.noise.iter().all(Option::is_some))
            .then(|| self.noise.iter().flatten().flatten().copied().collect())
    }
}

/// An RGB image, row-major from the top-left pixel, 3 bytes a pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width · height · 3` bytes.
    pub rgb: Vec<u8>,
}

/// Write `image` as a PNG file (atomically).
#[cfg(feature = "mujoco")]
pub fn write_png(image: &Image, path: &std::path::Path) -> Result<()> {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, image.width as u32, image.height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let failed = |e: png::EncodingError| {
            Error::Invalid(format!("{}: PNG encoding failed: {e}", path.display()))
        };
        let mut w = enc.write_header().map_err(failed)?;
        w.write_image_data(&image.rgb).map_err(failed)?;
    }
    crate::io::write_atomic(path, &bytes)
}

/// A place where a body acts: the sense–act interface a robot offers, in SI units.
pub trait World {
    /// The driven joints, in the order of every posture given or read.
    fn joints(&self) -> &[String];
    /// The markers the camera looks for (the schema's points), in [`Look`] order.
    fn markers(&self) -> &[String];
    /// Set the servos' target posture (rad or m, the encoders' reading to reach).
    fn command(&mut self, target: &[f64]) -> Result<()>;
    /// Let `seconds` of time pass under the current command.
    fn advance(&mut self, seconds: f64) -> Result<()>;
    /// Time since the last reset (s).
    fn time(&self) -> f64;
    /// Read the joint encoders (rad or m) into `q`.
    fn encoders(&mut self, q: &mut [f64]) -> Result<()>;
    /// Take one camera frame and find the markers in it.
    fn look(&mut self) -> Result<Look>;
    /// The last frame [`World::look`] took, where the camera gives pixels.
    fn frame(&self) -> Option<Image> {
        None
    }
    /// The camera's view as the robot is told it (its stated pose, intrinsics and how far in
    /// from the border a marker is found), where the camera's view is bounded: looks are
    /// planned with every marker inside it.
    fn view(&self) -> Option<View> {
        None
    }
    /// Back to the start: the start posture, at rest, time zero.
    fn reset(&mut self) -> Result<()>;
}

/// The judge of a world: its ground truth, for scoring only. Nothing that learns or controls
/// reads it.
pub trait Referee {
    /// Where the markers truly are now (m), in the frame the robot believes is its base (the
    /// truth seen through the camera's stated pose, noiselessly), `3·markers` values.
    fn true_markers(&mut self, x: &mut [f64]) -> Result<()>;
    /// Where the driven joints truly are now (m, a point on each one's axis: MuJoCo's joint
    /// anchors, the real body's joint frames), in the frame of [`Referee::true_markers`],
    /// `3·joints` values in [`World::joints`] order; for display only. Returns false where the
    /// world cannot say (then `x` is left as it was).
    fn true_joint_positions(&mut self, x: &mut [f64]) -> Result<bool> {
        let _ = x;
        Ok(false)
    }
}

/// A world with the assembly's parts in it: a fuse and a fuse box the experimenter places, and
/// a gripper on the hand.
pub trait PartsWorld: World {
    /// Put the fuse and the box upright at these places on the table (x, y, m), and open the
    /// gripper: the start of a trial.
    fn place_parts(&mut self, fuse_xy: [f64; 2], box_xy: [f64; 2]) -> Result<()>;
    /// Close (`true`) or open the gripper; says whether it holds the fuse, as a gripper's own
    /// sensor would.
    fn grip(&mut self, close: bool) -> Result<bool>;
    /// Whether the other arm's contacts with the box are a push (allowed) or a collision; a
    /// world without another arm ignores it.
    fn allow_push(&mut self, allowed: bool) {
        let _ = allowed;
    }
}

/// The assembly's judge: what the simulator knows of the parts and their contacts.
pub trait PartsReferee {
    /// Where the fuse sits against the hole now.
    fn seating(&mut self) -> Result<Seating>;
    /// Start watching the contacts afresh.
    fn reset_watch(&mut self);
    /// What the contacts did since [`PartsReferee::reset_watch`].
    fn watch(&self) -> Watch;
}

/// What the contacts did over a stretch of time (for judging).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Watch {
    /// Largest normal force between the fuse and the box (N).
    pub max_fuse_box_n: f64,
    /// Steps in which a robot's link touched the table, the floor, the box or the other parts
    /// (the gripper's own fuse excepted).
    pub robot_contacts: usize,
    /// The first such contact: the two geoms' bodies.
    pub first_robot_contact: Option<(String, String)>,
}

/// Where the fuse sits against its hole (m and deg).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seating {
    /// The fuse's bottom below the box's top (negative above it).
    pub depth: f64,
    /// The fuse's axis from the hole's centre at the fuse's bottom, along the box's x and y.
    pub across: [f64; 2],
    /// The fuse's axis from the vertical (deg).
    pub tilt_deg: f64,
    /// The fuse's bottom above the hole's floor.
    pub above_floor: f64,
}

impl Seating {
    /// The fuse's axis from the hole's centre at its bottom, across.
    pub fn lateral(&self) -> f64 {
        self.across[0].hypot(self.across[1])
    }
}

/// A world with its referee, as one object (the experiments hold any world behind it).
pub trait JudgedWorld: World + Referee {}

impl<W: World + Referee + ?Sized> JudgedWorld for W {}

/// How a commanded posture is waited for: until the encoders move less than `still` over one
/// `check` interval, or `timeout` has passed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settle {
    /// Interval between two encoder readings compared (s).
    pub check: f64,
    /// Largest change of any joint over one interval that counts as still (rad or m).
    pub still: f64,
    /// Longest wait (s).
    pub timeout: f64,
}

impl Default for Settle {
    fn default() -> Settle {
        Settle {
            check: 0.05,
            still: 1e-5,
            timeout: 3.0,
        }
    }
}

/// Command `target` and wait for the body to settle; the encoders' reading is left in `q`.
/// Returns the time waited (s).
pub fn move_to<W: World + ?Sized>(
    world: &mut W,
    target: &[f64],
    settle: &Settle,
    q: &mut [f64],
) -> Result<f64> {
    move_to_watched(world, target, settle, q, &mut |_| Ok(()))
}

/// [`move_to`], calling `watch` after each check interval (to record what the body did).
pub fn move_to_watched<W: World + ?Sized>(
    world: &mut W,
    target: &[f64],
    settle: &Settle,
    q: &mut [f64],
    watch: &mut dyn FnMut(&mut W) -> Result<()>,
) -> Result<f64> {
    world.command(target)?;
    let t0 = world.time();
    world.encoders(q)?;
    let mut before = q.to_vec();
    loop {
        world.advance(settle.check)?;
        watch(world)?;
        world.encoders(q)?;
        let moved = q
            .iter()
            .zip(&before)
            .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
        if moved <= settle.still || world.time() - t0 >= settle.timeout {
            return Ok(world.time() - t0);
        }
        before.copy_from_slice(q);
    }
}

/// Play a timed trajectory: each `(t, posture)` sample is commanded at its time (s, from now).
pub fn follow<W: World + ?Sized>(world: &mut W, samples: &[(f64, Vec<f64>)]) -> Result<()> {
    follow_watched(world, samples, &mut |_| Ok(()))
}

/// [`follow`], calling `watch` at each sample's time, before its command.
pub fn follow_watched<W: World + ?Sized>(
    world: &mut W,
    samples: &[(f64, Vec<f64>)],
    watch: &mut dyn FnMut(&mut W) -> Result<()>,
) -> Result<()> {
    let t0 = world.time();
    for (t, q) in samples {
        let wait = t0 + t - world.time();
        if wait > 0.0 {
            world.advance(wait)?;
        }
        watch(world)?;
        world.command(q)?;
    }
    Ok(())
}

/// What babbling through a world gave, with how it went.
#[derive(Debug, Clone)]
pub struct Babbled {
    /// The encoders' readings and the markers seen, for every complete look; and, for scoring
    /// only, the referee's truth at each.
    pub observed: Observed,
    /// Postures commanded.
    pub commanded: usize,
    /// Looks where some marker was hidden or out of view (left out).
    pub incomplete: usize,
    /// Simulated time spent (s).
    pub seconds: f64,
    /// Per complete look, each marker's covariance as the camera's detector states it (9 a
    /// marker, m², row-major); empty where the world states none.
    pub noise: Vec<f64>,
}

/// Babble through `world`: `looks` postures drawn as [`crate::babble::babble`] draws them for the
/// description `nominal` (uniform in its limits, or in `ranges`), each commanded and settled,
/// then the encoders read and the camera looked through. A look that misses a marker is left
/// out, so fewer than `looks` samples may come back.
pub fn babble<W: World + Referee + ?Sized>(
    world: &mut W,
    nominal: &Chain,
    looks: usize,
    seed: u64,
    ranges: Option<Vec<crate::kinematics::Limits>>,
    settle: &Settle,
    progress: &mut dyn FnMut(usize) -> bool,
) -> Result<Babbled> {
    check_matches(world, nominal)?;
    let (targets, data) = babble_targets(nominal, looks, seed, ranges, None)?;
    babble_through(world, nominal, &targets, data, settle, progress)
}

/// [`babble`] in the joints' limits with each posture first taken by `check` where the
/// description puts its markers and links ([`LookCheck::accepts_by`]); a refused one is drawn
/// again and never commanded, so no motion is spent on a look the check expects to miss a
/// marker. An error when the check takes almost none.
pub fn babble_checked<W: World + Referee + ?Sized>(
    world: &mut W,
    nominal: &Chain,
    looks: usize,
    seed: u64,
    check: &LookCheck,
    settle: &Settle,
    progress: &mut dyn FnMut(usize) -> bool,
) -> Result<Babbled> {
    check_matches(world, nominal)?;
    check.validate()?;
    let (targets, data) = babble_targets(nominal, looks, seed, None, Some(check))?;
    babble_through(world, nominal, &targets, data, settle, progress)
}

/// `looks` postures drawn from `seed` in `ranges`, each taken by `check` when given (drawn in
/// rounds of `looks`; the first round is [`crate::babble::babble`]'s own), and that first
/// round's data set emptied (its metadata says how the postures were drawn).
fn babble_targets(
    nominal: &Chain,
    looks: usize,
    seed: u64,
    ranges: Option<Vec<crate::kinematics::Limits>>,
    check: Option<&LookCheck>,
) -> Result<(Vec<f64>, crate::babble::Dataset)> {
    let n = nominal.dof();
    let mut targets = Vec::with_capacity(looks * n);
    let mut first = None;
    let mut draws = 0usize;
    let mut round = 0u64;
    while targets.len() < looks * n {
        let mut drawn = babble_postures(
            nominal,
            &BabbleParams {
                samples: looks,
                seed: seed.wrapping_add(round.wrapping_mul(0x9e37_79b9_7f4a_7c15)),
                ranges: ranges.clone(),
                ..BabbleParams::default()
            },
        )?;
        round += 1;
        for q in drawn.q.chunks_exact(n) {
            draws += 1;
            if check.is_none_or(|c| c.accepts_by(nominal, None, q)) {
                targets.extend_from_slice(q);
                if targets.len() == looks * n {
                    break;
                }
            }
        }
        if targets.len() < looks * n && draws >= 100 * looks {
            return Err(Error::Invalid(format!(
                "babbling: only {} of {draws} postures drawn passed the look check (the markers \
                 inside the camera's view, the links clear); move the camera so it sees the \
                 markers over the joints' range",
                targets.len() / n
            )));
        }
        if first.is_none() {
            drawn.q.clear();
            drawn.x.clear();
            first = Some(drawn);
        }
    }
    let data = match first {
        Some(d) => d,
        None => {
            let mut d = babble_postures(
                nominal,
                &BabbleParams {
                    samples: 0,
                    seed,
                    ..BabbleParams::default()
                },
            )?;
            d.q.clear();
            d
        }
    };
    Ok((targets, data))
}

/// Command, settle and look from each posture of `targets` in turn.
fn babble_through<W: World + Referee + ?Sized>(
    world: &mut W,
    nominal: &Chain,
    targets: &[f64],
    data: crate::babble::Dataset,
    settle: &Settle,
    progress: &mut dyn FnMut(usize) -> bool,
) -> Result<Babbled> {
    let n = nominal.dof();
    let looks = targets.len() / n.max(1);
    let mut seen = Seen::new(world, data);
    for (i, target) in targets.chunks_exact(n).enumerate() {
        if !progress(i) {
            return Err(Error::Invalid(format!(
                "babbling stopped after {i} of {looks} looks"
            )));
        }
        seen.look(world, target, settle)?;
    }
    Ok(seen.finish(world))
}

/// One look through [`Seen::look`]: the encoders' readings, and the markers' positions and
/// covariances where the frame showed every marker.
pub struct SeenLook<'a> {
    /// The joints as the encoders read them.
    pub q: &'a [f64],
    /// Every marker's position (m), where every one was seen.
    pub markers: Option<&'a [f64]>,
    /// Their covariances (9 values a marker, m²), while every complete look stated them.
    pub noise: Option<&'a [f64]>,
}

/// The looks made through a world so far: the encoders' readings and the markers seen at every
/// complete look, the referee's truth at each (for scoring), and the looks that missed a marker.
pub struct Seen {
    data: crate::babble::Dataset,
    noise: Vec<f64>,
    /// Whether every complete look so far came with its markers' covariances.
    stated: bool,
    truth: Vec<f64>,
    truth_now: Vec<f64>,
    q: Vec<f64>,
    commanded: usize,
    incomplete: usize,
    t0: f64,
}

impl Seen {
    /// None yet; `data` is empty, its metadata the description's.
    pub fn new<W: World + ?Sized>(world: &W, data: crate::babble::Dataset) -> Seen {
        Seen {
            data,
            noise: Vec::new(),
            stated: true,
            truth: Vec::new(),
            truth_now: vec![0.0; 3 * world.markers().len()],
            q: vec![0.0; world.joints().len()],
            commanded: 0,
            incomplete: 0,
            t0: world.time(),
        }
    }

    /// Command `target`, let it settle, read the encoders and look: the readings, and the
    /// markers' positions where the frame showed every one, with their covariances while every
    /// complete look stated them.
    pub fn look<W: World + Referee + ?Sized>(
        &mut self,
        world: &mut W,
        target: &[f64],
        settle: &Settle,
    ) -> Result<SeenLook<'_>> {
        move_to(world, target, settle, &mut self.q)?;
        self.commanded += 1;
        let look = world.look()?;
        if !look.complete() {
            self.incomplete += 1;
            return Ok(SeenLook {
                q: &self.q,
                markers: None,
                noise: None,
            });
        }
        self.data.q.extend_from_slice(&self.q);
        let at = self.data.x.len();
        for p in look.markers.iter().flatten() {
            self.data.x.extend_from_slice(p);
        }
        let stated = look.stated_noise();
        self.stated &= stated.is_some();
        let noise_at = self.noise.len();
        if self.stated {
            self.noise.extend(stated.into_iter().flatten());
        }
        world.true_markers(&mut self.truth_now)?;
        self.truth.extend_from_slice(&self.truth_now);
        Ok(SeenLook {
            q: &self.q,
            markers: Some(&self.data.x[at..]),
            noise: self.stated.then(|| &self.noise[noise_at..]),
        })
    }

    /// What the looks gave.
    pub fn finish<W: World + ?Sized>(mut self, world: &W) -> Babbled {
        let kept = self.data.q.len() / self.q.len().max(1);
        self.data.meta.samples = kept;
        Babbled {
            observed: Observed {
                data: self.data,
                truth: self.truth,
                outlier: vec![false; kept],
                dropped: self.incomplete,
            },
            commanded: self.commanded,
            incomplete: self.incomplete,
            seconds: world.time() - self.t0,
            noise: if self.stated && kept > 0 {
                self.noise
            } else {
                Vec::new()
            },
        }
    }
}

/// Refuse a world whose joints or markers are not the description's chain's.
pub fn check_matches<W: World + ?Sized>(world: &W, nominal: &Chain) -> Result<()> {
    let joints: Vec<&str> = nominal.joint_names().collect();
    let points: Vec<&str> = nominal.point_names().collect();
    if world.joints() != joints.as_slice() {
        return Err(Error::Invalid(format!(
            "the world drives joints {:?}, the description's chain '{}' has {:?}",
            world.joints(),
            nominal.name(),
            joints
        )));
    }
    if world.markers() != points.as_slice() {
        return Err(Error::Invalid(format!(
            "the world's camera looks for markers {:?}, the description's chain '{}' has points {:?}",
            world.markers(),
            nominal.name(),
            points
        )));
    }
    Ok(())
}
