//! The fuse-box assembly in a two-arm industrial cell (SPEC §6, the paper's Staubli cell): one
//! arm inserts, the other pushes. Both arms are the same learnt links schema (elbow, wrist, TCP)
//! and keep their gripper pointing down (an [`Upright`] wrist attractor). World = the inserting
//! arm's base frame.
//!
//! 1. look; imagine the inserter above the seen hole; if it cannot get there, imagine the
//!    smallest push toward it that brings the hole into reach;
//! 2. pick (inserter: above the seen fuse, then the TCP–fuse loop) and push (pusher: behind
//!    the seen box; one look at its finger and the box together sets how far it pushes; back
//!    to rest), scheduled from their imagined motions: together when the anticipated links keep
//!    the safety margin, else one after the other, else declined;
//! 3. look again; a further push first lifts the fuse clear of the pusher (declined if the
//!    arms would still come too close); lift, carry on a bump path over the box (checked
//!    against the waiting pusher), align with the loop, insert.
//!
//! Success criteria as in [`super::icub`]: pick — the true TCP within
//! [`AssemblyParams::grasp_tolerance_mm`] of the true fuse's centre; insertion — the true fuse's
//! axis within the hole's clearance of the true hole's centre. A trial also records the arms'
//! closest approach, imagined and executed (true bodies, the kept schedule).

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::{
    Approach, AssemblyOutcome, AssemblyParams, Failure, Grasp, ImaginedPlan, Stage, Step,
    StepMotion, carry_params, judge_insertion, seen_obstacles, shift_shape, to_mm,
};
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model};
use crate::pmp::preset::{self, Knowledge, Twin};
use crate::pmp::*;
use crate::schema::Schema;
use crate::tasks::align::{AlignParams, AlignRig, Upright};
use crate::tasks::avoid;
use crate::tasks::geometry::{P3, Shape, dist};
use crate::tasks::perception::Eye;
use crate::tasks::scene::Scene;
use crate::tasks::two_robots::{self, Motion, Robot};

/// The rest posture of both arms (deg): the gripper down, the TCP about 340 mm out and 690 mm
/// up, clear of the table.
pub const REST_DEG: [f64; 6] = [0.0, -30.0, 130.0, 0.0, 80.0, 0.0];
/// A reach counts as upright when the wrist is within this of straight above the TCP (deg).
pub const UPRIGHT_TILT_DEG: f64 = 10.0;
/// Each relaxation of the cell lasts this long (s); timelines are sampled at [`DT_S`].
const MOVE_S: f64 = 1.0;
/// How high the inserter lifts the fuse out of the pusher's way (mm).
const CLEAR_LIFT_MM: f64 = 200.0;
const DT_S: f64 = 0.02;
/// The arms' names in a replay.
const INSERTER: &str = "inserter";
const PUSHER: &str = "pusher";

/// The assembly's defaults for this cell: the TCP holds the fuse at its centre, a 30 mm
/// finger radius pushes, pushes up to 300 mm.
pub fn params() -> AssemblyParams {
    AssemblyParams {
        grasp_height_mm: 0.0,
        hand_radius_mm: 30.0,
        max_push_mm: 300.0,
        ..Default::default()
    }
}

/// The two arms, what they know, and the cell's safety margin.
pub struct PairCell {
    /// The arm that picks, carries and inserts the fuse.
    pub inserter: Robot,
    /// The arm that pushes the fuse box.
    pub pusher: Robot,
    /// The inserter's exact chain with the TCP: the true TCP pose.
    pub hand: Chain,
    /// Keeps both grippers pointing down: a wrist attractor held above the TCP goal.
    pub upright: Upright,
    /// Two arms' anticipated links closer than this count as a collision (mm): twice the
    /// schema's largest link error along imagined motions of this cell plus what perception
    /// corrects during a motion (the eye's bias and 3σ of its noise).
    pub safety_mm: f64,
    restarts: Vec<Vec<f64>>,
    known: Option<[f64; 6]>,
}

impl PairCell {
    /// The Staubli TX90L cell of `scene` (its `[pusher]` base) from a links schema.
    pub fn staubli(model: &Arc<Model>, links: &Schema, scene: &Scene) -> Result<PairCell> {
        PairCell::staubli_real(
            model,
            model,
            &Knowledge::Schema(Box::new(links.clone())),
            None,
            crate::schema::eval::training_ranges(links),
            scene,
        )
    }

    /// The cell on arms that are not their description: `knowledge` (the description `model`,
    /// or a links schema of the points elbow, wrist, tcp) drives the inserter, and the pusher too
    /// unless `pusher_knowledge` is given (a schema learnt in the pusher's own base frame);
    /// `truth` is what both really are; both arms work in `ranges` (a schema's training ranges)
    /// when given.
    pub fn staubli_real(
        model: &Arc<Model>,
        truth: &Arc<Model>,
        knowledge: &Knowledge,
        pusher_knowledge: Option<&Knowledge>,
        ranges: Option<Vec<crate::kinematics::Limits>>,
        scene: &Scene,
    ) -> Result<PairCell> {
        let pusher = scene.pusher.as_ref().ok_or_else(|| {
            Error::Invalid(format!(
                "scene '{}': a two-arm cell needs [pusher] (its base in the inserter's frame)",
                scene.name
            ))
        })?;
        let true_chain = Chain::named(truth.clone(), "arm")?;
        let twin_of = |k: &Knowledge| -> Result<Twin> {
            let mut twin = two_robots::tx90_links_twin(model, k, ranges.as_deref())?;
            if !Arc::ptr_eq(model, truth) {
                twin.truth = preset::single_chain(
                    &true_chain.with_points(&["elbow", "wrist", "tcp"])?,
                    &Knowledge::Exact,
                    1.0,
                )?;
                // Only where the schema was learnt: its training ranges are the arms' limits.
                if let Some(r) = &ranges {
                    twin.truth.restrict_limits(r)?;
                }
            }
            Ok(twin)
        };
        let twin = twin_of(knowledge)?;
        let pusher_twin = pusher_knowledge.map(twin_of).transpose()?;
        let rest: Vec<f64> = REST_DEG.iter().map(|d| d.to_radians()).collect();
        twin.body.check_posture(&rest)?;
        let hand = true_chain.with_points(&["tcp"])?;
        // The hand's height above the TCP, from the exact body at rest.
        let mut ws = twin.truth.workspace();
        twin.truth.positions(&mut ws, &rest)?;
        let (w, t) = (
            twin.truth.point_index("wrist")?,
            twin.truth.point_index("tcp")?,
        );
        let height = dist(
            [ws.x[3 * w], ws.x[3 * w + 1], ws.x[3 * w + 2]],
            [ws.x[3 * t], ws.x[3 * t + 1], ws.x[3 * t + 2]],
        );
        let mk =
            |base: Isometry3<f64>, twin: &Twin| two_robots::tx90(twin.clone(), base, rest.clone());
        let b = pusher.base_mm;
        let mut cell = PairCell {
            inserter: mk(Isometry3::identity(), &twin),
            pusher: mk(
                Isometry3::from_parts(
                    Translation3::new(b[0], b[1], b[2]),
                    UnitQuaternion::from_axis_angle(
                        &Vector3::z_axis(),
                        pusher.yaw_deg.to_radians(),
                    ),
                ),
                pusher_twin.as_ref().unwrap_or(&twin),
            ),
            hand,
            upright: Upright {
                point: "wrist".into(),
                height_mm: height,
                stiffness: 0.1,
            },
            safety_mm: 0.0,
            restarts: twin.body.random_postures(10, 5),
            known: match knowledge {
                Knowledge::Schema(links) => crate::schema::eval::training_box_mm(links),
                Knowledge::Exact => None,
            },
        };
        // The executed motion departs from the imagined one by the schema's link error and by
        // what the perception loop corrects once the arm moves (the eye's bias, noise at 3σ).
        let p = &scene.perception;
        let perceived = p.bias_mm + 3.0 * 3f64.sqrt() * p.noise_mm;
        cell.safety_mm = 2.0 * (cell.calibrate(scene)? + perceived);
        Ok(cell)
    }

    /// The schema's largest link error along 40 imagined upright reaches to random table goals
    /// of the scene's layout ranges (mm).
    fn calibrate(&self, scene: &Scene) -> Result<f64> {
        use rand::{RngExt, SeedableRng};
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        let l = scene.layouts.as_ref();
        let (xr, yr) = l.map_or(([500.0, 800.0], [-300.0, 300.0]), |l| {
            (
                [l.fuse_x_mm[0].min(l.box_x_mm[0]), l.fuse_x_mm[1]],
                l.fuse_y_mm,
            )
        });
        let mut worst: f64 = 0.0;
        for _ in 0..40 {
            let g = [
                r.random_range(xr[0]..=xr[1]),
                r.random_range(yr[0]..=yr[1]),
                scene.table_z_mm + r.random_range(20.0..=150.0),
            ];
            let m = self.relax(&self.inserter, &self.inserter.start, g, None, None, 20)?;
            let motion = Motion {
                delay_s: 0.0,
                tau_s: MOVE_S,
                q: m.path,
            };
            worst = worst.max(two_robots::link_error(&self.inserter, &motion)?);
        }
        Ok(worst)
    }

    fn to_base(robot: &Robot, x: P3) -> P3 {
        let p = robot
            .base
            .inverse_transform_point(&Point3::new(x[0], x[1], x[2]));
        [p.x, p.y, p.z]
    }

    fn to_world(robot: &Robot, x: P3) -> P3 {
        let p = robot.base * Point3::new(x[0], x[1], x[2]);
        [p.x, p.y, p.z]
    }

    fn fields(&self, robot: &Robot, goal_world: P3, joint: JointField) -> Result<Fields> {
        Ok(Fields {
            attractors: Upright::attractors(
                Some(&self.upright),
                &robot.twin.body,
                "tcp",
                Self::to_base(robot, goal_world),
            )?,
            joint,
        })
    }

    /// Imagines `robot` reaching `goal` (world, mm) upright from `q`, with restarts: the posture
    /// that gets there, if one does.
    pub fn imagine_reach(&self, robot: &Robot, q: &[f64], goal: P3) -> Result<Option<Vec<f64>>> {
        let local = Self::to_base(robot, goal);
        let trusted = crate::tasks::known::within(&self.known, local);
        if !trusted {
            return Ok(None);
        }
        let fields = self.fields(robot, goal, JointField::default())?;
        let mut r = Relaxation::new(&robot.twin.body);
        let mut best = Vec::new();
        let (s, _, _) = r.relax_with_restarts(
            &fields,
            q,
            &RelaxParams::default(),
            &self.restarts,
            &mut best,
        )?;
        let q = r.posture().to_vec();
        Ok(
            (s.verdict == Verdict::Reached && self.tilt_deg(robot, &q, true)? <= UPRIGHT_TILT_DEG)
                .then_some(q),
        )
    }

    /// The wrist's tilt from straight above the TCP at `q` (deg), imagined or true.
    pub fn tilt_deg(&self, robot: &Robot, q: &[f64], imagined: bool) -> Result<f64> {
        let net = if imagined {
            &robot.twin.body
        } else {
            &robot.twin.truth
        };
        let mut ws = net.workspace();
        net.positions(&mut ws, q)?;
        let (w, t) = (net.point_index("wrist")?, net.point_index("tcp")?);
        let v = [0, 1, 2].map(|k| ws.x[3 * w + k] - ws.x[3 * t + k]);
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        Ok((v[2] / n).clamp(-1.0, 1.0).acos().to_degrees())
    }

    /// Relaxes `robot`'s schema from `q` toward `goal` (world, mm) upright, pulled toward the
    /// posture `toward` imagination found (if any), along `path` (if any).
    fn relax(
        &self,
        robot: &Robot,
        q: &[f64],
        goal: P3,
        toward: Option<Vec<f64>>,
        path: Option<&VirtualPath>,
        steps: usize,
    ) -> Result<Moved> {
        let joint = JointField {
            rest: toward.map(|posture| RestPosture {
                posture,
                gain: 0.01,
            }),
            ..Default::default()
        };
        let mut fields = self.fields(robot, goal, joint)?;
        if let Some(p) = path {
            // The path's waypoints and bump direction in the robot's base frame.
            let rot = robot.base.rotation.inverse();
            let local = VirtualPath {
                legs: p
                    .legs
                    .iter()
                    .map(|l| {
                        let mut l = l.clone();
                        l.to = l.to.map(|x| Self::to_base(robot, x));
                        let u = rot * Vector3::new(l.up[0], l.up[1], l.up[2]);
                        l.up = [u.x, u.y, u.z];
                        l
                    })
                    .collect(),
            };
            fields.attractors[0] = fields.attractors[0].clone().along(local)?;
        }
        let mut r = Relaxation::new(&robot.twin.body);
        let mut tr = Trajectory::default();
        let params = RelaxParams {
            steps,
            ..Default::default()
        };
        r.relax(&fields, q, &params, Some(&mut tr))?;
        let path: Vec<Vec<f64>> = (0..tr.len()).map(|i| tr.q_at(i).to_vec()).collect();
        let t = robot.twin.truth.point_index("tcp")?;
        let mut ws = robot.twin.truth.workspace();
        let mut tcp = Vec::with_capacity(path.len());
        for q in &path {
            robot.twin.truth.positions(&mut ws, q)?;
            tcp.push(Self::to_world(
                robot,
                [ws.x[3 * t], ws.x[3 * t + 1], ws.x[3 * t + 2]],
            ));
        }
        Ok(Moved {
            q: r.posture().to_vec(),
            path,
            true_tcp: tcp,
        })
    }

    /// Imagines a reach and makes it: `None` when imagination says it cannot be done.
    fn reach(
        &self,
        robot: &Robot,
        q: &[f64],
        goal: P3,
        path: Option<&VirtualPath>,
        steps: usize,
    ) -> Result<Option<Moved>> {
        match self.imagine_reach(robot, q, goal)? {
            Some(qg) => Ok(Some(self.relax(robot, q, goal, Some(qg), path, steps)?)),
            None => Ok(None),
        }
    }

    fn tcp_pose(&self, q: &[f64]) -> Result<Isometry3<f64>> {
        let mut ws = self.hand.workspace();
        let mut pose = [Isometry3::identity()];
        self.hand.poses(&mut ws, q, &mut pose)?;
        Ok(pose[0])
    }
}

/// A relaxation's result: the final posture, the postures along it, the true TCP path (world).
struct Moved {
    q: Vec<f64>,
    path: Vec<Vec<f64>>,
    true_tcp: Vec<P3>,
}

/// An arm's postures over time: segments of equally spaced postures, each lasting its duration.
#[derive(Default, Clone)]
struct Timeline {
    segments: Vec<(Vec<Vec<f64>>, f64)>,
}

impl Timeline {
    fn push(&mut self, postures: Vec<Vec<f64>>, duration_s: f64) {
        if !postures.is_empty() {
            self.segments.push((postures, duration_s));
        }
    }

    fn duration_s(&self) -> f64 {
        self.segments.iter().map(|s| s.1).sum()
    }

    /// The timeline as a replay of `robot` from `start_s`.
    fn replay(&self, robot: usize, arm: &str, joints: &[String], start_s: f64) -> StepMotion {
        let mut m = StepMotion::new(robot, arm, joints, start_s);
        for (postures, d) in &self.segments {
            m.segment(postures, *d);
        }
        m
    }

    /// The timeline as a [`Motion`] sampled every [`DT_S`], starting after `delay_s`.
    fn motion(&self, delay_s: f64, rest: &[f64]) -> Motion {
        let total = self.duration_s();
        if self.segments.is_empty() || total <= 0.0 {
            return Motion {
                delay_s,
                tau_s: DT_S,
                q: vec![rest.to_vec()],
            };
        }
        let n = (total / DT_S).ceil() as usize;
        let mut q = Vec::with_capacity(n + 1);
        let mut out = vec![0.0; rest.len()];
        for i in 0..=n {
            let mut t = (i as f64 * DT_S).min(total);
            let mut k = 0;
            while k + 1 < self.segments.len() && t > self.segments[k].1 {
                t -= self.segments[k].1;
                k += 1;
            }
            let (seg, d) = &self.segments[k];
            let m = Motion {
                delay_s: 0.0,
                tau_s: *d,
                q: seg.clone(),
            };
            m.at(t, &mut out);
            q.push(out.clone());
        }
        Motion {
            delay_s,
            tau_s: total,
            q,
        }
    }
}

/// How imagination scheduled the pick and the push.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Schedule {
    /// No push was needed: the inserter works alone.
    InserterAlone,
    /// Both at once: their anticipated links keep the safety margin.
    Together,
    /// The pusher waits for the pick.
    InserterFirst,
    /// The inserter waits for the push.
    PusherFirst,
}

impl Schedule {
    /// The schedule's name in tables and files.
    pub fn label(self) -> &'static str {
        match self {
            Schedule::InserterAlone => "inserter alone",
            Schedule::Together => "together",
            Schedule::InserterFirst => "inserter first",
            Schedule::PusherFirst => "pusher first",
        }
    }
}

impl std::fmt::Display for Schedule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

/// What the arms did to each other in a trial.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmsOutcome {
    /// How pick and push were scheduled.
    pub schedule: Schedule,
    /// Imagined closest approach of the two arms' links under the kept schedule, the whole
    /// trial (mm).
    pub predicted_mm: f64,
    /// Imagined closest approach had pick and push run together (mm).
    pub predicted_together_mm: f64,
    /// The executed motions on the true bodies, the kept schedule (mm; < 0: they collided).
    pub executed_mm: f64,
    /// The executed pick and push on the true bodies had they run together (mm): what the
    /// schedule avoided, and the check on the prediction.
    pub executed_together_mm: f64,
    /// The cell's safety margin the schedule was chosen against (mm).
    pub safety_mm: f64,
    /// Where the imagined closest approach under the kept schedule happens
    /// (`predicted_mm`), on the trial's timeline.
    pub predicted: Option<Approach>,
    /// Where the imagined closest approach of pick and push together happens
    /// (`predicted_together_mm`).
    pub predicted_together: Option<Approach>,
    /// The first plan, pick and push together as imagined, where it was re-planned: the
    /// inserter's and the pusher's imagined motions.
    pub first_plan: Vec<StepMotion>,
}

impl ArmsOutcome {
    /// The executed motions collided on the true bodies (`executed_mm` < 0).
    pub fn collided(&self) -> bool {
        self.executed_mm < 0.0
    }
}

/// Where the push happens: the contact point behind the box (world, mm), the unit push
/// direction (horizontal, from the pusher's base toward the inserter's).
fn push_geometry(scene: &Scene, cell: &PairCell, seen_hole: P3, r: f64) -> (P3, P3, f64) {
    let pb = cell.pusher.base.translation.vector;
    let d = {
        let v = [-pb.x, -pb.y];
        let n = (v[0] * v[0] + v[1] * v[1]).sqrt().max(1e-9);
        [v[0] / n, v[1] / n, 0.0]
    };
    let b = &scene.fuse_box;
    // Half the box's extent along the push (an axis-aligned footprint).
    let half = 0.5 * (b.size_mm[0] * d[0].abs() + b.size_mm[1] * d[1].abs());
    let contact = [
        seen_hole[0] - d[0] * (half + r),
        seen_hole[1] - d[1] * (half + r),
        scene.table_z_mm + 0.5 * b.size_mm[2],
    ];
    (contact, d, half)
}

/// The pusher's waypoints for a push of `s` mm: above and behind the contact, behind it, along
/// the push, back off and up.
fn push_waypoints(contact: P3, d: P3, s: f64) -> [P3; 4] {
    let at = |back: f64, up: f64| {
        [
            contact[0] - d[0] * back,
            contact[1] - d[1] * back,
            contact[2] + up,
        ]
    };
    [
        at(30.0, 80.0),
        at(30.0, 0.0),
        at(-s, 0.0),
        at(-s + 40.0, 80.0),
    ]
}

/// How far the true TCP path (a finger of radius `r`) pushed the box centred at `c` (footprint
/// half extents along and across the push `half`, `across`, top `top_z`) along `d` (mm).
fn pushed_by(path: &[P3], c: [f64; 2], d: P3, half: f64, across: f64, top_z: f64, r: f64) -> f64 {
    let l = [-d[1], d[0]];
    path.iter()
        .filter(|p| {
            let lat = (p[0] - c[0]) * l[0] + (p[1] - c[1]) * l[1];
            lat.abs() <= across + r && p[2] - r <= top_z
        })
        .map(|p| half + r - ((c[0] - p[0]) * d[0] + (c[1] - p[1]) * d[1]))
        .fold(0.0, f64::max)
}

/// Runs the assembly once on `scene` in the two-arm cell, perception seeded by `seed`.
pub fn run(
    cell: &PairCell,
    scene: &Scene,
    seed: u64,
    p: &AssemblyParams,
) -> Result<AssemblyOutcome> {
    scene.validate()?;
    let mut eye = Eye::new(&scene.perception, scene.view_center(), seed)?;
    run_seen(cell, scene, &mut eye, scene.perception.noise_mm, p)
}

/// [`run`] seen by a given eye of noise `noise` mm per axis (a camera kept across trials).
pub fn run_seen(
    cell: &PairCell,
    scene: &Scene,
    eye: &mut Eye,
    noise: f64,
    p: &AssemblyParams,
) -> Result<AssemblyOutcome> {
    scene.validate()?;
    let mut out = AssemblyOutcome::empty();
    let fail = |mut o: AssemblyOutcome, stage: Stage, why: &str| {
        o.failure = Some(Failure::new(stage, why));
        Ok(o)
    };
    let (ins, pus) = (&cell.inserter, &cell.pusher);
    let up = |x: P3, h: f64| [x[0], x[1], x[2] + h];
    let over = |h: P3| up(h, p.approach_mm + p.grasp_height_mm);
    let mut scene = scene.clone();
    let fuse = scene.fuse_center();
    let mut q = ins.start.clone();
    let mut qp = pus.start.clone();

    // 1. Look; does the hole need a push?
    let seen_fuse = eye.see(fuse);
    let mut seen_hole = eye.see(scene.hole());
    let Some(mut push) = smallest_push(cell, &scene, seen_hole, &q, p)? else {
        return fail(
            out,
            Stage::Imagination,
            "no push brings the box into the inserter's reach",
        );
    };

    // 2. Pick (inserter) and push (pusher), imagined first to schedule them.
    let above = up(seen_fuse, p.grasp_height_mm + 60.0);
    let Some(to_above) = cell.reach(ins, &q, above, None, 60)? else {
        return fail(
            out,
            Stage::Imagination,
            "the fuse is out of the inserter's reach",
        );
    };
    let mut pick_imagined = Timeline::default();
    pick_imagined.push(to_above.path.clone(), MOVE_S);
    let close_in = cell.relax(
        ins,
        &to_above.q,
        up(seen_fuse, p.grasp_height_mm),
        None,
        None,
        30,
    )?;
    pick_imagined.push(close_in.path, MOVE_S);
    let mut push_line = Timeline::default();
    if push > 0.0 {
        let (contact, d, _) = push_geometry(&scene, cell, seen_hole, p.hand_radius_mm);
        match plan_push(cell, &qp, contact, d, push)? {
            Ok(moves) => {
                for m in moves {
                    push_line.push(m.path, MOVE_S);
                }
            }
            Err(k) => {
                return fail(
                    out,
                    Stage::Imagination,
                    &format!("push: waypoint {k} out of the pusher's reach"),
                );
            }
        }
    }
    let m_pick = pick_imagined.motion(0.0, &ins.start);
    let m_push = push_line.motion(0.0, &pus.start);
    let together_at = approach_at(cell, &m_pick, &m_push, true, 0.0)?;
    let together = together_at.distance_mm;
    let (schedule, pick_delay, push_delay) = if push == 0.0 {
        (Schedule::InserterAlone, 0.0, 0.0)
    } else if together >= cell.safety_mm {
        (Schedule::Together, 0.0, 0.0)
    } else {
        let later = push_line.motion(m_pick.end_s(), &pus.start);
        let a = clearance(cell, &m_pick, &later, true)?;
        if a >= cell.safety_mm {
            (Schedule::InserterFirst, 0.0, m_pick.end_s())
        } else {
            let later = pick_imagined.motion(m_push.end_s(), &ins.start);
            let b = clearance(cell, &later, &m_push, true)?;
            if b < cell.safety_mm {
                return fail(
                    out,
                    Stage::Imagination,
                    "no schedule of pick and push keeps the arms apart",
                );
            }
            (Schedule::PusherFirst, m_push.end_s(), 0.0)
        }
    };
    let mut predicted_at = approach_at(
        cell,
        &pick_imagined.motion(pick_delay, &ins.start),
        &push_line.motion(push_delay, &pus.start),
        true,
        0.0,
    )?;
    let mut predicted = predicted_at.distance_mm;
    // The plan imagined first, kept to show beside the schedule that replaced it.
    let first_plan = if matches!(schedule, Schedule::InserterFirst | Schedule::PusherFirst) {
        vec![
            pick_imagined.replay(0, INSERTER, &ins.twin.body.joints, 0.0),
            push_line.replay(1, PUSHER, &pus.twin.body.joints, 0.0),
        ]
    } else {
        Vec::new()
    };

    // Execute the pick.
    let mut ins_line = Timeline::default();
    ins_line.push(to_above.path.clone(), MOVE_S);
    passed(&mut out.inserter_postures, &to_above.path);
    let ins_motion = |start: f64| StepMotion::new(0, INSERTER, &ins.twin.body.joints, start);
    let mut motion = ins_motion(pick_delay);
    motion.segment(&to_above.path, MOVE_S);
    let mut clock = motion.end_s();
    out.steps.push(Step {
        name: "reach above the fuse".into(),
        palm_path: to_above.true_tcp.clone(),
        motion,
    });
    q = to_above.q.clone();
    let pick_rig = AlignRig {
        body: &ins.twin.body,
        hand: &cell.hand,
        grasp_mm: [0.0; 3],
        upright: Some(cell.upright.clone()),
    };
    let a = pick_rig.align(
        &q,
        fuse,
        eye,
        noise,
        &AlignParams {
            tolerance_mm: p.grasp_tolerance_mm,
            approach_mm: [0.0, 0.0, p.grasp_height_mm],
            ..Default::default()
        },
    )?;
    for w in a.postures.windows(2) {
        ins_line.push(w.to_vec(), MOVE_S);
    }
    out.inserter_postures.extend(a.postures.iter().cloned());
    q = a.q.clone();
    out.hand_sightings = a.sightings();
    let mut motion = ins_motion(clock);
    motion.segment(&a.postures, loops_s(&a.postures));
    clock = motion.end_s();
    out.steps.push(Step {
        name: "close in on the fuse (TCP–fuse loop)".into(),
        palm_path: a.loops.iter().map(|l| l.true_fuse).collect(),
        motion,
    });
    let grasped_at = clock;
    let pose = cell.tcp_pose(&q)?;
    let tcp = to_mm(pose * Point3::origin());
    out.grasp_error_mm = dist(tcp, up(fuse, p.grasp_height_mm));
    out.pick = out.grasp_error_mm <= p.grasp_tolerance_mm;
    // Execute the push.
    let mut push_done = Timeline::default();
    if push > 0.0 {
        let Some(moves) = execute_push(cell, &scene, eye, &qp, seen_hole, push, p)? else {
            return fail(
                out,
                Stage::Imagination,
                "push: the contact seen is out of the pusher's reach",
            );
        };
        for m in &moves {
            push_done.push(m.path.clone(), MOVE_S);
        }
        qp = moves.last().map_or(qp, |m| m.q.clone());
        let end = push_box(&mut scene, cell, seen_hole, &moves, p, &mut out, push_delay);
        clock = clock.max(end);
        out.pushed = true;
    }
    let mut executed = clearance(
        cell,
        &ins_line.motion(pick_delay, &ins.start),
        &push_done.motion(push_delay, &pus.start),
        false,
    )?;
    let executed_together = clearance(
        cell,
        &ins_line.motion(0.0, &ins.start),
        &push_done.motion(0.0, &pus.start),
        false,
    )?;
    let mut arms = ArmsOutcome {
        schedule,
        predicted_mm: predicted,
        predicted_together_mm: together,
        executed_mm: executed,
        executed_together_mm: executed_together,
        safety_mm: cell.safety_mm,
        predicted: Some(predicted_at),
        predicted_together: (push > 0.0).then_some(together_at),
        first_plan,
    };
    if !out.pick {
        out.arms = Some(arms);
        return fail(out, Stage::Pick, "the TCP missed the fuse");
    }
    // The fuse now sits where the TCP truly holds it, fixed in the TCP frame.
    let local =
        pose.inverse_transform_point(&Point3::new(fuse[0] * 1e-3, fuse[1] * 1e-3, fuse[2] * 1e-3));
    let grasp_mm = [local.x * 1e3, local.y * 1e3, local.z * 1e3];
    out.grasp = Some(Grasp {
        at_s: grasped_at,
        hand: "tcp".into(),
        fuse_in_hand_mm: grasp_mm,
    });

    // 3. Look again; push again while the hole is still out of reach (the inserter holds).
    let mut pushes = usize::from(push > 0.0);
    let mut lifted = false;
    seen_hole = eye.see(scene.hole());
    loop {
        match smallest_push(cell, &scene, seen_hole, &q, p)? {
            Some(0.0) => break,
            Some(s) if pushes < p.max_pushes => push = s,
            _ => {
                out.arms = Some(arms);
                return fail(
                    out,
                    Stage::Imagination,
                    "the box is still out of reach after the pushes",
                );
            }
        }
        pushes += 1;
        let (contact, d, _) = push_geometry(&scene, cell, seen_hole, p.hand_radius_mm);
        let mut line = Timeline::default();
        let Ok(planned) = plan_push(cell, &qp, contact, d, push)? else {
            out.arms = Some(arms);
            return fail(
                out,
                Stage::Imagination,
                "push again: out of the pusher's reach",
            );
        };
        for m in planned {
            line.push(m.path, MOVE_S);
        }
        let held = |q: &[f64]| Motion {
            delay_s: 0.0,
            tau_s: DT_S,
            q: vec![q.to_vec()],
        };
        let planned_push = line.motion(0.0, &pus.start);
        let mut clear_at = approach_at(cell, &held(&q), &planned_push, true, clock)?;
        let mut clear = clear_at.distance_mm;
        if clear < cell.safety_mm && !lifted {
            // Re-route: the inserter lifts the fuse out of the pusher's way first.
            let mut ws = ins.twin.body.workspace();
            ins.twin.body.positions(&mut ws, &q)?;
            let t = ins.twin.body.point_index("tcp")?;
            let goal = up(
                [ws.x[3 * t], ws.x[3 * t + 1], ws.x[3 * t + 2]],
                CLEAR_LIFT_MM,
            );
            let Some(m) = cell.reach(ins, &q, goal, None, 30)? else {
                out.arms = Some(arms);
                return fail(
                    out,
                    Stage::Imagination,
                    "push again: the inserter cannot lift clear",
                );
            };
            let (mi, still) = (
                Timeline {
                    segments: vec![(m.path.clone(), MOVE_S)],
                }
                .motion(0.0, &ins.start),
                held(&qp),
            );
            let lift_at = approach_at(cell, &mi, &still, true, clock)?;
            predicted = predicted.min(lift_at.distance_mm);
            closer(&mut predicted_at, lift_at);
            executed = executed.min(clearance(cell, &mi, &still, false)?);
            passed(&mut out.inserter_postures, &m.path);
            q = m.q.clone();
            let mut motion = ins_motion(clock);
            motion.segment(&m.path, MOVE_S);
            clock = motion.end_s();
            out.steps.push(Step {
                name: "lift the fuse out of the pusher's way".into(),
                palm_path: m.true_tcp,
                motion,
            });
            lifted = true;
            clear_at = approach_at(cell, &held(&q), &planned_push, true, clock)?;
            clear = clear_at.distance_mm;
        }
        if clear < cell.safety_mm {
            out.arms = Some(arms);
            return fail(
                out,
                Stage::Imagination,
                "push again: the arms would come within the safety margin",
            );
        }
        let Some(moves) = execute_push(cell, &scene, eye, &qp, seen_hole, push, p)? else {
            out.arms = Some(arms);
            return fail(
                out,
                Stage::Imagination,
                "push again: the contact seen is out of the pusher's reach",
            );
        };
        let mut done = Timeline::default();
        for m in &moves {
            done.push(m.path.clone(), MOVE_S);
        }
        qp = moves.last().map_or(qp, |m| m.q.clone());
        let e = done.motion(0.0, &pus.start);
        predicted = predicted.min(clear);
        closer(&mut predicted_at, clear_at);
        executed = executed.min(clearance(cell, &held(&q), &e, false)?);
        clock = push_box(&mut scene, cell, seen_hole, &moves, p, &mut out, clock);
        seen_hole = eye.see(scene.hole());
    }

    // Lift, then carry over the box and the obstacles (as seen), for the fuse at the TCP.
    let raised = seen_obstacles(&scene, eye, seen_hole, p.grasp_height_mm);
    let mut phase2 = Timeline::default();
    let mut phase2_imagined = Timeline::default();
    let mut ws = ins.twin.body.workspace();
    ins.twin.body.positions(&mut ws, &q)?;
    let t = ins.twin.body.point_index("tcp")?;
    let tcp_fm = [ws.x[3 * t], ws.x[3 * t + 1], ws.x[3 * t + 2]];
    let lift = up(tcp_fm, 40.0);
    let m = cell.relax(ins, &q, lift, None, None, 20)?;
    q = m.q.clone();
    passed(&mut out.inserter_postures, &m.path);
    let phase2_s = clock;
    let mut motion = ins_motion(clock);
    motion.segment(&m.path, MOVE_S);
    clock = motion.end_s();
    phase2.push(m.path.clone(), MOVE_S);
    phase2_imagined.push(m.path, MOVE_S);
    out.steps.push(Step {
        name: "lift the fuse".into(),
        palm_path: m.true_tcp,
        motion,
    });
    let avoid_p = carry_params(&scene);
    let goal = over(seen_hole);
    let Some(plan) = avoid::plan(lift, goal, &raised, &avoid_p)? else {
        out.arms = Some(arms);
        return fail(out, Stage::Path, "no path over the obstacles to the hole");
    };
    let Some(m) = cell.reach(ins, &q, goal, Some(&plan.path), 100)? else {
        out.arms = Some(arms);
        return fail(
            out,
            Stage::Imagination,
            "the hole is out of the inserter's reach",
        );
    };
    // The carry is checked against the waiting pusher before it runs.
    let carry = Timeline {
        segments: vec![(m.path.clone(), 2.0 * MOVE_S)],
    }
    .motion(0.0, &ins.start);
    let waiting = Motion {
        delay_s: 0.0,
        tau_s: DT_S,
        q: vec![qp.clone()],
    };
    if clearance(cell, &carry, &waiting, true)? < cell.safety_mm {
        out.arms = Some(arms);
        return fail(
            out,
            Stage::Imagination,
            "the carry would come within the safety margin of the pusher",
        );
    }
    q = m.q.clone();
    passed(&mut out.inserter_postures, &m.path);
    let mut motion = ins_motion(clock);
    motion.segment(&m.path, 2.0 * MOVE_S);
    clock = motion.end_s();
    phase2.push(m.path.clone(), 2.0 * MOVE_S);
    phase2_imagined.push(m.path, 2.0 * MOVE_S);
    out.steps.push(Step {
        name: "carry the fuse over the hole".into(),
        palm_path: m.true_tcp,
        motion,
    });

    // Align, then insert: a second alignment just above the hole, then straight down.
    let rig = AlignRig {
        body: &ins.twin.body,
        hand: &cell.hand,
        grasp_mm,
        upright: Some(cell.upright.clone()),
    };
    let low = 0.5 * scene.fuse.height_mm + 2.0;
    // The insert step replays the second alignment, then the way down.
    let mut insert_motion = ins_motion(clock);
    for (approach, tol) in [(p.approach_mm, 5.0), (low, p.insert_tolerance_mm)] {
        let a = rig.align(
            &q,
            scene.hole(),
            eye,
            noise,
            &AlignParams {
                approach_mm: [0.0, 0.0, approach],
                tolerance_mm: tol,
                ..Default::default()
            },
        )?;
        out.align_loops += a.loops.len();
        for w in a.postures.windows(2) {
            phase2.push(w.to_vec(), MOVE_S);
        }
        out.inserter_postures.extend(a.postures.iter().cloned());
        q = a.q.clone();
        if approach == p.approach_mm {
            let mut motion = ins_motion(clock);
            motion.segment(&a.postures, loops_s(&a.postures));
            clock = motion.end_s();
            insert_motion = ins_motion(clock);
            out.steps.push(Step {
                name: "align (perception loop)".into(),
                palm_path: a.loops.iter().map(|l| l.true_fuse).collect(),
                motion,
            });
        } else {
            insert_motion.segment(&a.postures, loops_s(&a.postures));
        }
    }
    ins.twin.body.positions(&mut ws, &q)?;
    let down = [ws.x[3 * t], ws.x[3 * t + 1], ws.x[3 * t + 2] - low];
    let m = cell.relax(ins, &q, down, None, None, 20)?;
    q = m.q.clone();
    passed(&mut out.inserter_postures, &m.path);
    insert_motion.segment(&m.path, MOVE_S);
    phase2.push(m.path, MOVE_S);
    out.steps.push(Step {
        name: "insert".into(),
        palm_path: m.true_tcp,
        motion: insert_motion,
    });
    // The pusher waits at rest through the insertion.
    let still = Motion {
        delay_s: 0.0,
        tau_s: DT_S,
        q: vec![qp.clone()],
    };
    let rest = ins.start.clone();
    let phase2_at = approach_at(
        cell,
        &phase2_imagined.motion(0.0, &rest),
        &still,
        true,
        phase2_s,
    )?;
    predicted = predicted.min(phase2_at.distance_mm);
    closer(&mut predicted_at, phase2_at);
    executed = executed.min(clearance(cell, &phase2.motion(0.0, &rest), &still, false)?);
    arms.predicted_mm = predicted;
    arms.predicted = Some(predicted_at);
    arms.executed_mm = executed;
    out.arms = Some(arms);

    let pose = cell.tcp_pose(&q)?;
    judge_insertion(&mut out, &scene, &pose, grasp_mm);
    Ok(out)
}

/// The smallest push (a multiple of 20 mm up to the largest allowed; 0: none needed) that
/// brings the hole seen at `seen_hole` within the inserter's upright reach from `q`, imagined.
fn smallest_push(
    cell: &PairCell,
    scene: &Scene,
    seen_hole: P3,
    q: &[f64],
    p: &AssemblyParams,
) -> Result<Option<f64>> {
    let (_, d, _) = push_geometry(scene, cell, seen_hole, p.hand_radius_mm);
    let mut s = 0.0;
    while s <= p.max_push_mm {
        let h = [
            seen_hole[0] + d[0] * s,
            seen_hole[1] + d[1] * s,
            seen_hole[2] + p.approach_mm + p.grasp_height_mm,
        ];
        if cell.imagine_reach(&cell.inserter, q, h)?.is_some() {
            return Ok(Some(s));
        }
        s += 20.0;
    }
    Ok(None)
}

/// The closest approach of the inserter's motion `a` and the pusher's `b` (mm), through the
/// schema (`imagined`) or the true bodies.
fn clearance(cell: &PairCell, a: &Motion, b: &Motion, imagined: bool) -> Result<f64> {
    Ok(two_robots::closest_approach(&cell.inserter, a, &cell.pusher, b, imagined, DT_S)?.0)
}

/// [`clearance`] with when and where, for motions that start `start_s` into the trial.
fn approach_at(
    cell: &PairCell,
    a: &Motion,
    b: &Motion,
    imagined: bool,
    start_s: f64,
) -> Result<Approach> {
    let (d, t, pa, pb) =
        two_robots::closest_approach_points(&cell.inserter, a, &cell.pusher, b, imagined, DT_S)?;
    Ok(Approach {
        distance_mm: d,
        t_s: start_s + t,
        inserter_mm: pa,
        pusher_mm: pb,
    })
}

/// Keeps the closer of `best` and `a` (the earlier where they tie, as `f64::min` keeps the
/// distance).
fn closer(best: &mut Approach, a: Approach) {
    if a.distance_mm < best.distance_mm {
        *best = a;
    }
}

/// How long a perception loop's moves take on the timeline: [`MOVE_S`] each.
fn loops_s(postures: &[Vec<f64>]) -> f64 {
    MOVE_S * postures.len().saturating_sub(1) as f64
}

/// Imagines the pusher's push of `s` mm from `q` (every waypoint, then back to rest): the
/// moves, or the first waypoint out of reach.
fn plan_push(
    cell: &PairCell,
    q: &[f64],
    contact: P3,
    d: P3,
    s: f64,
) -> Result<std::result::Result<Vec<Moved>, usize>> {
    let pus = &cell.pusher;
    let mut q = q.to_vec();
    let mut moves = Vec::new();
    for (k, g) in push_waypoints(contact, d, s).into_iter().enumerate() {
        let Some(m) = cell.reach(pus, &q, g, None, 40)? else {
            return Ok(Err(k));
        };
        q = m.q.clone();
        moves.push(m);
    }
    moves.push(back_to_rest(cell, &q)?);
    Ok(Ok(moves))
}

fn back_to_rest(cell: &PairCell, q: &[f64]) -> Result<Moved> {
    let pus = &cell.pusher;
    let home = PairCell::to_world(pus, home_tcp(pus)?);
    cell.relax(pus, q, home, Some(pus.start.clone()), None, 40)
}

/// Pushes the box (truly as in `scene`, seen through `seen_hole`) by `s` mm: the pusher goes
/// above and behind the seen contact, then looks at its finger and the box together (their
/// shared bias cancels in the gap between them) and pushes from where its finger truly is; backs
/// off and returns to rest. `None` when a goal is out of the pusher's reach.
fn execute_push(
    cell: &PairCell,
    scene: &Scene,
    eye: &mut Eye,
    q: &[f64],
    seen_hole: P3,
    s: f64,
    p: &AssemblyParams,
) -> Result<Option<Vec<Moved>>> {
    let pus = &cell.pusher;
    let (contact, d, half) = push_geometry(scene, cell, seen_hole, p.hand_radius_mm);
    let w = push_waypoints(contact, d, s);
    let mut q = q.to_vec();
    let mut moves = Vec::new();
    for g in &w[..2] {
        let Some(m) = cell.reach(pus, &q, *g, None, 40)? else {
            return Ok(None);
        };
        q = m.q.clone();
        moves.push(m);
    }
    let mut ws = pus.twin.body.workspace();
    pus.twin.body.positions(&mut ws, &q)?;
    let t = pus.twin.body.point_index("tcp")?;
    let finger = PairCell::to_world(pus, [ws.x[3 * t], ws.x[3 * t + 1], ws.x[3 * t + 2]]);
    let truly = *moves[1].true_tcp.last().unwrap_or(&finger);
    let (seen_finger, seen_box) = (eye.see(truly), eye.see(scene.hole()));
    let gap = (seen_box[0] - seen_finger[0]) * d[0] + (seen_box[1] - seen_finger[1]) * d[1]
        - half
        - p.hand_radius_mm;
    let along = |x: f64, up: f64| [finger[0] + d[0] * x, finger[1] + d[1] * x, finger[2] + up];
    for g in [along(gap + s, 0.0), along(gap + s - 40.0, 80.0)] {
        let Some(m) = cell.reach(pus, &q, g, None, 40)? else {
            return Ok(None);
        };
        q = m.q.clone();
        moves.push(m);
    }
    moves.push(back_to_rest(cell, &q)?);
    Ok(Some(moves))
}

/// The pusher's TCP at rest, in its base frame (mm, from its schema).
fn home_tcp(robot: &Robot) -> Result<P3> {
    let mut ws = robot.twin.body.workspace();
    robot.twin.body.positions(&mut ws, &robot.start)?;
    let t = robot.twin.body.point_index("tcp")?;
    Ok([ws.x[3 * t], ws.x[3 * t + 1], ws.x[3 * t + 2]])
}

/// Where the camera can look at an arm along a motion it ran: ten postures and its end.
fn passed(postures: &mut Vec<Vec<f64>>, path: &[Vec<f64>]) {
    let every = (path.len() / 10).max(1);
    postures.extend(path.iter().step_by(every).cloned());
    postures.extend(path.last().cloned());
}

/// Moves the true box by what the pusher's true TCP paths did to it; records the push.
fn push_box(
    scene: &mut Scene,
    cell: &PairCell,
    seen_hole: P3,
    moves: &[Moved],
    p: &AssemblyParams,
    out: &mut AssemblyOutcome,
    start_s: f64,
) -> f64 {
    let (_, d, half) = push_geometry(scene, cell, seen_hole, p.hand_radius_mm);
    let b = &scene.fuse_box;
    let across = 0.5 * (b.size_mm[0] * d[1].abs() + b.size_mm[1] * d[0].abs());
    let top = scene.table_z_mm + b.size_mm[2];
    let mut moved_total = 0.0;
    for m in moves {
        passed(&mut out.pusher_postures, &m.path);
        let c = scene.fuse_box.position_mm;
        let moved = pushed_by(&m.true_tcp, c, d, half, across, top, p.hand_radius_mm);
        scene.fuse_box.position_mm = [c[0] + d[0] * moved, c[1] + d[1] * moved];
        moved_total += moved;
    }
    out.push_mm += moved_total;
    out.box_end_mm = Some(scene.fuse_box.position_mm);
    let names = [
        "pusher above behind the box",
        "pusher behind the box",
        "push the box",
        "pusher backs off",
        "pusher back to rest",
    ];
    let mut clock = start_s;
    for (k, m) in moves.iter().enumerate() {
        let mut motion = StepMotion::new(1, PUSHER, &cell.pusher.twin.body.joints, clock);
        motion.segment(&m.path, MOVE_S);
        clock = motion.end_s();
        out.steps.push(Step {
            name: names.get(k).copied().unwrap_or("pusher").into(),
            palm_path: m.true_tcp.clone(),
            motion,
        });
    }
    clock
}

/// Imagines the assembly of `scene` in the two-arm cell from one look (seeded by `seed`, as
/// [`run`]'s first look): the pick, the push and the pusher's waypoints, the path over the box.
pub fn imagine_plan(
    cell: &PairCell,
    scene: &Scene,
    seed: u64,
    p: &AssemblyParams,
) -> Result<ImaginedPlan> {
    scene.validate()?;
    let mut eye = Eye::new(&scene.perception, scene.view_center(), seed)?;
    let (ins, pus) = (&cell.inserter, &cell.pusher);
    let up = |x: P3, h: f64| [x[0], x[1], x[2] + h];
    let over = |h: P3| up(h, p.approach_mm + p.grasp_height_mm);
    let seen_fuse = eye.see(scene.fuse_center());
    let seen_hole = eye.see(scene.hole());
    let pick = cell.imagine_reach(ins, &ins.start, up(seen_fuse, p.grasp_height_mm + 60.0))?;
    let mut plan = ImaginedPlan {
        pick_reachable: pick.is_some(),
        push_mm: None,
        push_reachable: false,
        bump_mm: None,
        feasible: false,
    };
    let (contact, d, _) = push_geometry(scene, cell, seen_hole, p.hand_radius_mm);
    plan.push_mm = smallest_push(cell, scene, seen_hole, &ins.start, p)?;
    let Some(push) = plan.push_mm else {
        return Ok(plan);
    };
    plan.push_reachable = push == 0.0 || {
        let mut q = pus.start.clone();
        let mut ok = true;
        for g in push_waypoints(contact, d, push) {
            match cell.imagine_reach(pus, &q, g)? {
                Some(qq) => q = qq,
                None => {
                    ok = false;
                    break;
                }
            }
        }
        ok
    };
    let hole = [
        seen_hole[0] + d[0] * push,
        seen_hole[1] + d[1] * push,
        seen_hole[2],
    ];
    let h = scene.hole();
    let mut obstacles: Vec<Shape> = scene.obstacle.clone();
    obstacles.push(shift_shape(
        &scene.box_shape(),
        [hole[0] - h[0], hole[1] - h[1], hole[2] - h[2]],
    ));
    let raised: Vec<Shape> = obstacles
        .iter()
        .map(|o| shift_shape(o, [0.0, 0.0, p.grasp_height_mm]))
        .collect();
    let avoid_p = carry_params(scene);
    let lift = up(seen_fuse, p.grasp_height_mm + 40.0);
    plan.bump_mm =
        avoid::plan(lift, over(hole), &raised, &avoid_p)?.map(|pl| pl.path.legs[0].bump_mm);
    plan.feasible = plan.pick_reachable && plan.push_reachable && plan.bump_mm.is_some();
    Ok(plan)
}
