//! The fuse-box assembly in a physical world (the `World` seam, with parts and a gripper): the
//! fuse is seen, picked, carried over the box and pushed into its hole, and the world's referee
//! judges it by contact, not by a tolerance on positions: the fuse seated on the hole's floor,
//! the contact force between fuse and box bounded, no link touching anything else.
//!
//! One pipeline serves every cell (the iCub's right arm with its left arm beside it, or two
//! industrial arms): the inserting arm is a [`Body`] on some of the world's joints, and every
//! other joint holds its command. What the pipeline knows comes from the encoders and the
//! camera. Every correction is relative: the hand (or the held fuse) and its goal are seen in
//! one frame, so the camera's pose error cancels.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::body::Body;
use crate::error::{Error, Result};
use crate::world::{Look, PartsReferee, PartsWorld, Referee, Settle, World, follow, move_to};

/// How a physical assembly runs and is judged.
#[derive(Debug, Clone, PartialEq)]
pub struct PhysicalParams {
    /// Most corrections through the camera per stage.
    pub corrections: usize,
    /// A stage is done when the camera sees what is left below this (m).
    pub tolerance: f64,
    /// The hand comes this far above the grasp before closing in (m).
    pub above: f64,
    /// The fuse is lifted this far over the box's top to be carried (m).
    pub carry_clearance: f64,
    /// The fuse's bottom is aligned this far over the hole before insertion (m).
    pub approach: f64,
    /// The fuse is let go this far above the hole's floor (m): a fuse held by its knob and
    /// pushed onto the floor would buckle.
    pub release_above: f64,
    /// Seated: the fuse's bottom at most this far above the hole's floor (m).
    pub seat_tolerance: f64,
    /// Seated: the fuse's axis at most this far from the vertical (deg).
    pub max_tilt_deg: f64,
    /// Success: the fuse and the box never pressed harder than this (N).
    pub max_force_n: f64,
    /// The insertion goes down in moves of at most this (m).
    pub descent_step: f64,
    /// How the settled postures are waited for.
    pub settle: Settle,
    /// Time given to a swinging fuse before it is looked at, and to a released one (s).
    pub swing_s: f64,
}

impl Default for PhysicalParams {
    fn default() -> Self {
        PhysicalParams {
            corrections: 6,
            tolerance: 0.0015,
            above: 0.12,
            carry_clearance: 0.05,
            approach: 0.02,
            release_above: 0.002,
            seat_tolerance: 0.003,
            max_tilt_deg: 15.0,
            max_force_n: 40.0,
            descent_step: 0.005,
            settle: Settle {
                check: 0.05,
                still: 2e-5,
                timeout: 2.0,
            },
            swing_s: 0.4,
        }
    }
}

/// The arm that does the assembly: a body over some of the world's joints.
pub struct Arm {
    /// What drives it: the description or a learnt schema of its chain, the hand its first
    /// point.
    pub body: Body,
    /// Where each of its joints is among the world's.
    pub joints: Vec<usize>,
}

/// What the pipeline is told of the parts' design (m): what a user knows of a fixture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Design {
    /// The fuse's height.
    pub fuse_height: f64,
    /// The radius of the markers (the fuse's knob is one, on its top).
    pub marker_radius: f64,
    /// The gripper holds the knob's centre this far under the hand's marker.
    pub gap: f64,
    /// The box's height.
    pub box_height: f64,
    /// The hole's depth.
    pub hole_depth: f64,
    /// Half the hole's side, and the fuse's radius: the clearance is their difference.
    pub hole_half: f64,
    /// The fuse's radius.
    pub fuse_radius: f64,
    /// Where the box's fiducial is from the hole's top centre (the box upright).
    pub fiducial: [f64; 3],
}

/// The stage a trial ended in, when it failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PhysicalStage {
    /// The camera did not see the fuse or the hole at the start.
    See,
    /// The gripper closed on nothing.
    Pick,
    /// The fuse ended off its seat (on the rim, tilted, or short of the floor).
    Insert,
    /// Seated, but pressed harder than the bound.
    Force,
    /// A link touched the table, the box or the floor.
    Collision,
}

/// One trial's outcome, as the world's referee judged it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PhysicalOutcome {
    /// Success: seated, the force bounded, no collision.
    pub success: bool,
    /// Where it failed, if it did.
    pub failed: Option<PhysicalStage>,
    /// The fuse's bottom above the hole's floor at the end (mm).
    pub above_floor_mm: f64,
    /// The fuse's axis from the hole's centre (mm).
    pub lateral_mm: f64,
    /// The fuse's tilt (deg).
    pub tilt_deg: f64,
    /// The largest contact force between fuse and box (N).
    pub max_force_n: f64,
    /// Steps with a link touching anything but the held fuse.
    pub robot_contacts: usize,
    /// The first such contact.
    pub first_contact: Option<String>,
    /// Corrections made through the camera, over all stages.
    pub corrections: usize,
    /// Looks taken.
    pub looks: usize,
    /// Simulated time of the trial (s).
    pub seconds: f64,
}

/// A trial's layout: where the fuse and the box stand on the table (x, y; m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layout {
    /// The fuse.
    pub fuse: [f64; 2],
    /// The box's footprint's centre.
    pub fuse_box: [f64; 2],
}

/// Ranges of random layouts (m), and the least distance between fuse and box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LayoutRanges {
    /// The fuse's x and y ranges.
    pub fuse: [[f64; 2]; 2],
    /// The box's x and y ranges.
    pub fuse_box: [[f64; 2]; 2],
    /// Least distance between them.
    pub min_separation: f64,
}

impl LayoutRanges {
    /// A layout drawn at random (seeded).
    pub fn draw(&self, seed: u64) -> Result<Layout> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x001a_7007);
        let mut pick = |r: [f64; 2]| r[0] + (r[1] - r[0]) * rng.random::<f64>();
        for _ in 0..1000 {
            let l = Layout {
                fuse: [pick(self.fuse[0]), pick(self.fuse[1])],
                fuse_box: [pick(self.fuse_box[0]), pick(self.fuse_box[1])],
            };
            let d = (l.fuse[0] - l.fuse_box[0]).hypot(l.fuse[1] - l.fuse_box[1]);
            if d >= self.min_separation {
                return Ok(l);
            }
        }
        Err(Error::Invalid(format!(
            "no layout keeps fuse and box {:.0} mm apart in these ranges",
            self.min_separation * 1e3
        )))
    }
}

/// The running state of one trial: the commands held, the offsets learnt by looking.
struct Trial<'a, W: ?Sized> {
    world: &'a mut W,
    arm: &'a Arm,
    params: &'a PhysicalParams,
    command: Vec<f64>,
    encoders: Vec<f64>,
    /// Where the hand is commanded to, minus where it was wanted: what the camera taught.
    offset: [f64; 3],
    corrections: usize,
    looks: usize,
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn norm(a: [f64; 3]) -> f64 {
    a.iter().map(|v| v * v).sum::<f64>().sqrt()
}

impl<W: World + ?Sized> Trial<'_, W> {
    /// Relax the arm toward `target` (the hand, m) and play the motion through the servos,
    /// every other joint holding its command; wait for it to settle.
    fn move_hand(&mut self, target: [f64; 3]) -> Result<()> {
        self.world.encoders(&mut self.encoders)?;
        let limits = self.arm.body.limits();
        let q: Vec<f64> = self
            .arm
            .joints
            .iter()
            .zip(&limits)
            .map(|(&i, (lo, hi))| self.encoders[i].clamp(*lo, *hi))
            .collect();
        let (reach, motion) = self.arm.body.motion_from(target, &q, 50.0)?;
        let samples: Vec<(f64, Vec<f64>)> = (0..motion.len())
            .map(|k| {
                let mut all = self.command.clone();
                for (&i, v) in self.arm.joints.iter().zip(motion.q_at(k)) {
                    all[i] = *v;
                }
                (motion.t_s[k], all)
            })
            .collect();
        follow(self.world, &samples)?;
        for (&i, v) in self.arm.joints.iter().zip(&reach.q) {
            self.command[i] = *v;
        }
        move_to(
            self.world,
            &self.command,
            &self.params.settle,
            &mut self.encoders,
        )?;
        Ok(())
    }

    /// Bring the hand to where `wanted` says it should be, closing the loop through the
    /// camera: `error` tells from a look how far the hand still has to go (`None`: it cannot
    /// tell). `want` is the hand's goal as last seen, to start from with what was learnt.
    fn servo(
        &mut self,
        want: [f64; 3],
        wait_s: f64,
        error: &dyn Fn(&Look) -> Option<[f64; 3]>,
    ) -> Result<()> {
        let mut target = add(want, self.offset);
        for k in 0..=self.params.corrections {
            self.move_hand(target)?;
            if k == self.params.corrections {
                break;
            }
            if wait_s > 0.0 {
                self.world.advance(wait_s)?;
            }
            let look = self.world.look()?;
            self.looks += 1;
            let Some(e) = error(&look) else { break };
            if norm(e) <= self.params.tolerance {
                break;
            }
            target = add(target, e);
            self.offset = add(self.offset, e);
            self.corrections += 1;
        }
        Ok(())
    }
}

/// Run one trial of the assembly in `world`: the parts placed as `layout` says, `arm` picking
/// the fuse and inserting it (the world's markers: the hand first, the fuse's knob and the box's
/// fiducial last).
/// The world's referee judges the end.
pub fn run<W: PartsWorld + PartsReferee + Referee + ?Sized>(
    world: &mut W,
    arm: &Arm,
    design: &Design,
    layout: &Layout,
    params: &PhysicalParams,
) -> Result<PhysicalOutcome> {
    let n = world.markers().len();
    if n < 3 {
        return Err(Error::Invalid(format!(
            "an assembly world shows the hand, the fuse and the hole: {n} markers"
        )));
    }
    let (hand, knob, fiducial) = (0, n - 2, n - 1);
    world.reset()?;
    world.place_parts(layout.fuse, layout.fuse_box)?;
    let t0 = world.time();
    let mut command = vec![0.0; world.joints().len()];
    world.encoders(&mut command)?;
    world.command(&command)?;
    world.advance(params.swing_s)?;
    world.reset_watch();
    let mut trial = Trial {
        encoders: command.clone(),
        command,
        world,
        arm,
        params,
        offset: [0.0; 3],
        corrections: 0,
        looks: 0,
    };
    let d = *design;
    let first = trial.world.look()?;
    trial.looks += 1;
    let (Some(knob0), Some(fid0)) = (first.markers[knob], first.markers[fiducial]) else {
        return finish(trial, t0, d, Some(PhysicalStage::See));
    };
    let hole_top = |fid: [f64; 3]| sub(fid, d.fiducial);
    let hole0 = hole_top(fid0);
    // Pick: over the knob, then down, each time the hand against the knob as seen.
    let grasp = |k: [f64; 3]| add(k, [0.0, 0.0, d.gap]);
    let above = [0.0, 0.0, params.above];
    trial.servo(add(grasp(knob0), above), 0.0, &|l: &Look| {
        Some(sub(add(grasp(l.markers[knob]?), above), l.markers[hand]?))
    })?;
    trial.servo(grasp(knob0), 0.0, &|l: &Look| {
        Some(sub(grasp(l.markers[knob]?), l.markers[hand]?))
    })?;
    if !trial.world.grip(true)? {
        return finish(trial, t0, d, Some(PhysicalStage::Pick));
    }
    // Carry: up, over the hole, then down to the approach, the held knob against the hole.
    let knob_over =
        |top: [f64; 3], h: f64| add(top, [0.0, 0.0, h + d.fuse_height + d.marker_radius]);
    let carry_h = params.carry_clearance.max(params.approach);
    let up = add(grasp(knob0), [0.0, 0.0, carry_h + d.box_height]);
    trial.move_hand(add(up, trial.offset))?;
    let over = grasp(knob_over(hole0, carry_h));
    trial.move_hand(add(over, trial.offset))?;
    // The held knob as seen, or where the gripper holds it under the seen hand.
    let held = |l: &Look| l.markers[knob].or(l.markers[hand].map(|h| sub(h, [0.0, 0.0, d.gap])));
    let aligned = |l: &Look| {
        let top = hole_top(l.markers[fiducial].unwrap_or(fid0));
        Some(sub(knob_over(top, params.approach), held(l)?))
    };
    trial.servo(
        grasp(knob_over(hole0, params.approach)),
        params.swing_s,
        &aligned,
    )?;
    // Insert: straight down past the floor, then let go.
    let last = trial.world.look()?;
    trial.looks += 1;
    let seen_hole = last.markers[fiducial].map_or(hole0, hole_top);
    let knob_now = held(&last);
    // The last correction's residue, as seen, is taken out across on the way down.
    let down = knob_now.map_or([0.0; 3], |k| sub(knob_over(seen_hole, params.approach), k));
    let target = add(
        grasp(knob_over(seen_hole, -d.hole_depth + params.release_above)),
        add(trial.offset, [down[0], down[1], 0.0]),
    );
    // Down a straight line in short moves: one long relaxation through servos that lag bows
    // the path by more than the hole's clearance.
    let from = add(
        grasp(knob_over(seen_hole, params.approach)),
        add(trial.offset, [down[0], down[1], 0.0]),
    );
    let steps = ((from[2] - target[2]).abs() / params.descent_step)
        .ceil()
        .max(1.0) as usize;
    for k in 1..=steps {
        let f = k as f64 / steps as f64;
        trial.move_hand([
            from[0] + f * (target[0] - from[0]),
            from[1] + f * (target[1] - from[1]),
            from[2] + f * (target[2] - from[2]),
        ])?;
    }
    trial.world.grip(false)?;
    trial.world.advance(params.swing_s)?;
    finish(trial, t0, d, None)
}

fn finish<W: PartsWorld + PartsReferee + ?Sized>(
    trial: Trial<'_, W>,
    t0: f64,
    d: Design,
    failed: Option<PhysicalStage>,
) -> Result<PhysicalOutcome> {
    let Trial {
        world,
        params,
        corrections,
        looks,
        ..
    } = trial;
    let s = world.seating()?;
    let w = world.watch();
    let seated = s.above_floor <= params.seat_tolerance
        && s.above_floor >= -params.seat_tolerance
        && s.across[0].abs().max(s.across[1].abs()) <= d.hole_half - d.fuse_radius + 1e-3
        && s.tilt_deg <= params.max_tilt_deg;
    let failed = failed.or(if !seated {
        Some(PhysicalStage::Insert)
    } else if w.max_fuse_box_n > params.max_force_n {
        Some(PhysicalStage::Force)
    } else if w.robot_contacts > 0 {
        Some(PhysicalStage::Collision)
    } else {
        None
    });
    Ok(PhysicalOutcome {
        success: failed.is_none(),
        failed,
        above_floor_mm: s.above_floor * 1e3,
        lateral_mm: s.lateral() * 1e3,
        tilt_deg: s.tilt_deg,
        max_force_n: w.max_fuse_box_n,
        robot_contacts: w.robot_contacts,
        first_contact: w.first_robot_contact.map(|(a, b)| format!("{a} - {b}")),
        corrections,
        looks,
        seconds: world.time() - t0,
    })
}

/// `n` trials, trial `i` on the layout drawn from `seed + i`; `progress(i)` returns false to
/// stop.
#[allow(clippy::too_many_arguments)]
pub fn trials_in<W: PartsWorld + PartsReferee + Referee + ?Sized>(
    world: &mut W,
    arm: &Arm,
    design: &Design,
    ranges: &LayoutRanges,
    n: usize,
    seed: u64,
    params: &PhysicalParams,
    progress: &mut dyn FnMut(usize) -> bool,
) -> Result<Vec<PhysicalOutcome>> {
    let mut outcomes = Vec::with_capacity(n.min(1 << 16));
    for i in 0..n {
        if !progress(i) {
            return Err(Error::Invalid(format!("stopped after {i} of {n} trials")));
        }
        let layout = ranges.draw(seed.wrapping_add(i as u64))?;
        outcomes.push(run(world, arm, design, &layout, params)?);
    }
    Ok(outcomes)
}
