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
    /// Most pushes of the box per trial.
    pub max_pushes: usize,
    /// A push is tried in multiples of this, up to `max_push` (m).
    pub push_step: f64,
    /// The longest push (m).
    pub max_push: f64,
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
            max_pushes: 2,
            push_step: 0.02,
            max_push: 0.3,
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

/// The other arm of a cell: it pushes the box into the inserting arm's reach, driven by its
/// description, closing the loop on its finger's marker against the box's as the camera sees
/// them.
pub struct Pusher {
    /// Its chain, the finger its first point, in its own base frame.
    pub arm: Arm,
    /// Its base in the frame the camera reports in (the inserting arm's base, as the robot
    /// believes it).
    pub base: nalgebra::Isometry3<f64>,
    /// Its finger's marker among the world's.
    pub marker: usize,
    /// The finger's radius: a solid ball, its marker (m).
    pub finger_radius: f64,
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
    /// Half the box's footprint along x and y.
    pub box_half: [f64; 2],
}

impl Design {
    /// The hole's top centre, from where the box's fiducial is.
    fn hole_top(&self, fid: [f64; 3]) -> [f64; 3] {
        sub(fid, self.fiducial)
    }

    /// Where the hand holds a knob at `k`.
    fn grasp(&self, k: [f64; 3]) -> [f64; 3] {
        add(k, [0.0, 0.0, self.gap])
    }

    /// The knob of an upright fuse whose bottom is `h` over the hole's top at `top`.
    fn knob_over(&self, top: [f64; 3], h: f64) -> [f64; 3] {
        add(top, [0.0, 0.0, h + self.fuse_height + self.marker_radius])
    }
}

/// Which of a world's markers are the hand, the fuse's knob and the box's fiducial.
#[derive(Debug, Clone, Copy)]
struct Marks {
    hand: usize,
    knob: usize,
    fiducial: usize,
}

impl Marks {
    /// The held knob as seen, or where the gripper holds it under the seen hand.
    fn held(&self, d: &Design, l: &Look) -> Option<[f64; 3]> {
        l.markers[self.knob].or(l.markers[self.hand].map(|h| sub(h, [0.0, 0.0, d.gap])))
    }
}

/// The stage a trial ended in, when it failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PhysicalStage {
    /// The camera did not see the fuse or the hole at the start.
    See,
    /// The box was out of the inserting arm's reach, and no push brought it in (none found,
    /// none left, the finger not seen over the box, or the box not seen after).
    Push,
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
    /// Pushes of the box by the other arm.
    pub pushes: usize,
    /// How far the box moved, as the camera saw it (m).
    pub pushed_m: f64,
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
    d: Design,
    m: Marks,
    /// The posture every joint is commanded to hold.
    command: Vec<f64>,
    /// The posture the trial started from.
    rest: Vec<f64>,
    encoders: Vec<f64>,
    /// Where the hand is commanded to, minus where it was wanted: what the camera taught.
    offset: [f64; 3],
    corrections: usize,
    looks: usize,
    pushes: usize,
    pushed: f64,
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

fn lerp(a: [f64; 3], b: [f64; 3], f: f64) -> [f64; 3] {
    [
        a[0] + f * (b[0] - a[0]),
        a[1] + f * (b[1] - a[1]),
        a[2] + f * (b[2] - a[2]),
    ]
}

impl<W: World + ?Sized> Trial<'_, W> {
    /// Relax `arm` toward `target` (its first point, in its own base frame, m) and play the
    /// motion through the servos, every other joint holding its command; wait for it to settle.
    fn move_arm(&mut self, arm: &Arm, target: [f64; 3]) -> Result<()> {
        self.world.encoders(&mut self.encoders)?;
        let limits = arm.body.limits();
        let q: Vec<f64> = arm
            .joints
            .iter()
            .zip(&limits)
            .map(|(&i, (lo, hi))| self.encoders[i].clamp(*lo, *hi))
            .collect();
        let (reach, motion) = arm.body.motion_from(target, &q, 50.0)?;
        let samples: Vec<(f64, Vec<f64>)> = (0..motion.len())
            .map(|k| {
                let mut all = self.command.clone();
                for (&i, v) in arm.joints.iter().zip(motion.q_at(k)) {
                    all[i] = *v;
                }
                (motion.t_s[k], all)
            })
            .collect();
        follow(self.world, &samples)?;
        for (&i, v) in arm.joints.iter().zip(&reach.q) {
            self.command[i] = *v;
        }
        self.hold()
    }

    /// Wait for the body to settle at the held command.
    fn hold(&mut self) -> Result<()> {
        move_to(
            self.world,
            &self.command,
            &self.params.settle,
            &mut self.encoders,
        )?;
        Ok(())
    }

    /// The inserting arm's hand toward `target` (m).
    fn move_hand(&mut self, target: [f64; 3]) -> Result<()> {
        let arm = self.arm;
        self.move_arm(arm, target)
    }

    /// The pusher's finger toward `target` (m, in the camera's frame).
    fn move_finger(&mut self, p: &Pusher, target: [f64; 3]) -> Result<()> {
        let t = p.base.inverse() * nalgebra::Point3::from(target);
        self.move_arm(&p.arm, [t.x, t.y, t.z])
    }

    fn look(&mut self) -> Result<Look> {
        self.looks += 1;
        self.world.look()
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
            let look = self.look()?;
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

    /// Whether the inserting arm, imagined, brings the hand to `target` (m).
    fn reaches(&self, target: [f64; 3]) -> Result<bool> {
        Ok(self.arm.body.reach(add(target, self.offset))?.reached())
    }
}

impl<W: PartsWorld + ?Sized> Trial<'_, W> {
    /// The stages, in order; the stage that failed, if one did.
    fn stages(&mut self, pusher: Option<&Pusher>) -> Result<Option<PhysicalStage>> {
        let first = self.look()?;
        let (Some(knob0), Some(mut fid0)) =
            (first.markers[self.m.knob], first.markers[self.m.fiducial])
        else {
            return Ok(Some(PhysicalStage::See));
        };
        let d = self.d;
        let over = |fid| d.grasp(d.knob_over(d.hole_top(fid), self.params.approach));
        while !self.reaches(over(fid0))? {
            let Some(p) = pusher.filter(|_| self.pushes < self.params.max_pushes) else {
                return Ok(Some(PhysicalStage::Push));
            };
            let Some(s) = self.smallest_push(p, over(fid0))? else {
                return Ok(Some(PhysicalStage::Push));
            };
            match self.push(p, s, fid0)? {
                Some(f) => fid0 = f,
                None => return Ok(Some(PhysicalStage::Push)),
            }
        }
        if !self.pick(knob0)? {
            return Ok(Some(PhysicalStage::Pick));
        }
        self.carry_and_align(knob0, fid0)?;
        self.insert(fid0)?;
        Ok(None)
    }

    /// Pick: over the knob, then down, each time the hand against the knob as seen; close.
    fn pick(&mut self, knob0: [f64; 3]) -> Result<bool> {
        let (d, m) = (self.d, self.m);
        let above = [0.0, 0.0, self.params.above];
        for lift in [above, [0.0; 3]] {
            self.servo(add(d.grasp(knob0), lift), 0.0, &|l: &Look| {
                Some(sub(
                    add(d.grasp(l.markers[m.knob]?), lift),
                    l.markers[m.hand]?,
                ))
            })?;
        }
        self.world.grip(true)
    }

    /// Carry: up, over the hole, then down to the approach, the held knob against the hole.
    fn carry_and_align(&mut self, knob0: [f64; 3], fid0: [f64; 3]) -> Result<()> {
        let (p, d, m) = (self.params, self.d, self.m);
        let hole0 = d.hole_top(fid0);
        let carry_h = p.carry_clearance.max(p.approach);
        let up = add(d.grasp(knob0), [0.0, 0.0, carry_h + d.box_height]);
        self.move_hand(add(up, self.offset))?;
        let over = d.grasp(d.knob_over(hole0, carry_h));
        self.move_hand(add(over, self.offset))?;
        let aligned = |l: &Look| {
            let top = d.hole_top(l.markers[m.fiducial].unwrap_or(fid0));
            Some(sub(d.knob_over(top, p.approach), m.held(&d, l)?))
        };
        let want = d.grasp(d.knob_over(hole0, p.approach));
        self.servo(want, p.swing_s, &aligned)
    }

    /// Insert: straight down past the floor in short moves, then let go.
    fn insert(&mut self, fid0: [f64; 3]) -> Result<()> {
        let (p, d, m) = (self.params, self.d, self.m);
        let last = self.look()?;
        let seen_hole = d.hole_top(last.markers[m.fiducial].unwrap_or(fid0));
        // The last correction's residue, as seen, is taken out across on the way down.
        let over = d.knob_over(seen_hole, p.approach);
        let down = m.held(&d, &last).map_or([0.0; 3], |k| sub(over, k));
        let across = add(self.offset, [down[0], down[1], 0.0]);
        let target = add(
            d.grasp(d.knob_over(seen_hole, -d.hole_depth + p.release_above)),
            across,
        );
        // One long relaxation through servos that lag bows the path by more than the hole's
        // clearance.
        let from = add(d.grasp(over), across);
        let steps = ((from[2] - target[2]).abs() / p.descent_step)
            .ceil()
            .max(1.0) as usize;
        for k in 1..=steps {
            self.move_hand(lerp(from, target, k as f64 / steps as f64))?;
        }
        self.world.grip(false)?;
        self.world.advance(p.swing_s)
    }

    /// The smallest push (a multiple of [`PhysicalParams::push_step`]) after which the
    /// inserting arm, imagined, brings the hand to `over`; none within the longest push.
    fn smallest_push(&self, p: &Pusher, over: [f64; 3]) -> Result<Option<f64>> {
        let d = p.direction();
        let n = (self.params.max_push / self.params.push_step).floor() as usize;
        for k in 1..=n {
            let s = k as f64 * self.params.push_step;
            if self.reaches(add(over, [d[0] * s, d[1] * s, 0.0]))? {
                return Ok(Some(s));
            }
        }
        Ok(None)
    }

    /// The pusher puts its finger behind the box (seen by its fiducial `fid`), against the
    /// box as seen, pushes it `s` along its direction, backs off and goes back to rest. The
    /// box's fiducial seen after; `None` when the finger was never seen over the box or the
    /// box not after.
    fn push(&mut self, p: &Pusher, s: f64, fid: [f64; 3]) -> Result<Option<[f64; 3]>> {
        /// The finger starts this far behind the box (m), comes down from this far over that
        /// place, pushes in moves of this, and backs off this far.
        const BACK: f64 = 0.03;
        const OVER: f64 = 0.08;
        const STEP: f64 = 0.01;
        const OFF: f64 = 0.04;
        let dir = p.direction();
        let d3 = [dir[0], dir[1], 0.0];
        let (d, fiducial) = (self.d, self.m.fiducial);
        let (corrections, tol) = (self.params.corrections, self.params.tolerance);
        let back = d.box_half[0] * dir[0].abs() + d.box_half[1] * dir[1].abs() + p.finger_radius;
        // Behind the box, the finger's centre a quarter of its radius over the box's top: it
        // meets the top edge nearly level and keeps clear of the table.
        let behind = |f: [f64; 3]| {
            let top = d.hole_top(f);
            let z = top[2] + 0.25 * p.finger_radius;
            let b = back + BACK;
            [top[0] - dir[0] * b, top[1] - dir[1] * b, z]
        };
        // Over the place first, then down to it, the finger against the box as seen each time.
        let mut offset = [0.0; 3];
        let mut want = behind(fid);
        let mut seen_once = false;
        for up in [OVER, 0.0] {
            for k in 0..=corrections {
                self.move_finger(p, add(add(want, [0.0, 0.0, up]), offset))?;
                if k == corrections {
                    break;
                }
                let l = self.look()?;
                let Some(seen) = l.markers[p.marker] else {
                    if !seen_once {
                        // No push goes down blind.
                        self.rest_pusher(p)?;
                        return Ok(None);
                    }
                    break;
                };
                seen_once = true;
                // The arm over the box may hide its fiducial; the box has not moved yet.
                want = behind(l.markers[fiducial].unwrap_or(fid));
                let e = sub(add(want, [0.0, 0.0, up]), seen);
                if norm(e) <= tol {
                    break;
                }
                offset = add(offset, e);
                self.corrections += 1;
            }
        }
        // Along the push in short moves, the box's contact allowed.
        let from = add(want, offset);
        let to = add(from, [d3[0] * (BACK + s), d3[1] * (BACK + s), 0.0]);
        self.world.allow_push(true);
        let steps = ((BACK + s) / STEP).ceil() as usize;
        for k in 1..=steps {
            self.move_finger(p, lerp(from, to, k as f64 / steps as f64))?;
        }
        self.move_finger(p, add(to, [-d3[0] * OFF, -d3[1] * OFF, OVER]))?;
        self.world.allow_push(false);
        self.rest_pusher(p)?;
        self.pushes += 1;
        let l = self.look()?;
        Ok(l.markers[fiducial].inspect(|f| {
            self.pushed += (f[0] - fid[0]).hypot(f[1] - fid[1]);
        }))
    }
}

impl<W: World + ?Sized> Trial<'_, W> {
    /// The pusher back to the posture it started the trial in.
    fn rest_pusher(&mut self, p: &Pusher) -> Result<()> {
        for &i in &p.arm.joints {
            self.command[i] = self.rest[i];
        }
        self.hold()?;
        self.world.advance(self.params.swing_s)
    }
}

impl Pusher {
    /// The push's direction: level, from the pusher's base toward the inserting arm's.
    pub fn direction(&self) -> [f64; 2] {
        let b = self.base.translation.vector;
        let n = b.x.hypot(b.y).max(1e-9);
        [-b.x / n, -b.y / n]
    }
}

/// Run one trial of the assembly in `world`: the parts placed as `layout` says, `arm` picking
/// the fuse and inserting it, `pusher` (when the cell has one) pushing the box into its reach
/// first when imagination says it is out of it. The world's markers: the hand first, the
/// fuse's knob and the box's fiducial last. The world's referee judges the end.
pub fn run<W: PartsWorld + PartsReferee + Referee + ?Sized>(
    world: &mut W,
    arm: &Arm,
    pusher: Option<&Pusher>,
    design: &Design,
    layout: &Layout,
    params: &PhysicalParams,
) -> Result<PhysicalOutcome> {
    let n = world.markers().len();
    if n < 3 || pusher.is_some_and(|p| p.marker + 2 >= n) {
        return Err(Error::Invalid(format!(
            "an assembly world shows the hand, the fuse and the hole (and the pusher's finger \
             between): {n} markers"
        )));
    }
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
        rest: command.clone(),
        command,
        world,
        arm,
        params,
        d: *design,
        m: Marks {
            hand: 0,
            knob: n - 2,
            fiducial: n - 1,
        },
        offset: [0.0; 3],
        corrections: 0,
        looks: 0,
        pushes: 0,
        pushed: 0.0,
    };
    let failed = trial.stages(pusher)?;
    finish(trial, t0, failed)
}

fn finish<W: PartsWorld + PartsReferee + ?Sized>(
    trial: Trial<'_, W>,
    t0: f64,
    failed: Option<PhysicalStage>,
) -> Result<PhysicalOutcome> {
    let Trial {
        world,
        params,
        d,
        corrections,
        looks,
        pushes,
        pushed,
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
        pushes,
        pushed_m: pushed,
        seconds: world.time() - t0,
    })
}

/// `n` trials, trial `i` on the layout drawn from `seed + i`; `progress(i)` returns false to
/// stop.
#[allow(clippy::too_many_arguments)]
pub fn trials_in<W: PartsWorld + PartsReferee + Referee + ?Sized>(
    world: &mut W,
    arm: &Arm,
    pusher: Option<&Pusher>,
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
        outcomes.push(run(world, arm, pusher, design, &layout, params)?);
    }
    Ok(outcomes)
}
