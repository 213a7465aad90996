//! The fuse-box assembly in a two-arm industrial cell (SPEC §6, the paper's Staubli cell): the
//! kinematic pipeline's stages with one arm inserting (`TcpArm`) and the other pushing
//! (`schedule::Pusher`, its schedule and clearances; `push`, its push). Both arms are the same learnt links schema (elbow, wrist, TCP)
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

mod push;
mod schedule;

use push::{push_geometry, push_waypoints, smallest_push};

pub use super::run;
pub use schedule::{ArmsOutcome, Schedule};

use super::kinematic::{self, CellPlan, Inserter, InserterNames, MOVE_S, Moved, Relax, up};
use super::{AssemblyCell, AssemblyParams, CellRef, ImaginedPlan};
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model};
use crate::pmp::preset::{self, Knowledge, Twin};
use crate::pmp::*;
use crate::schema::Schema;
use crate::tasks::align::{AlignRig, Upright};
use crate::tasks::geometry::{P3, dist};
use crate::tasks::scene::Scene;
use crate::tasks::two_robots::{self, Motion, Robot};

/// The rest posture of both arms (deg): the gripper down, the TCP about 340 mm out and 690 mm
/// up, clear of the table.
pub const REST_DEG: [f64; 6] = [0.0, -30.0, 130.0, 0.0, 80.0, 0.0];
/// A reach counts as upright when the wrist is within this of straight above the TCP (deg).
pub const UPRIGHT_TILT_DEG: f64 = 10.0;
/// The arms' timelines are sampled this often (s).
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
            let m = self.relax(&self.inserter, &self.inserter.start, Relax::to(g, 20))?;
            let motion = Motion {
                delay_s: 0.0,
                tau_s: MOVE_S,
                q: m.path,
            };
            worst = worst.max(two_robots::link_error(&self.inserter, &motion)?);
        }
        Ok(worst)
    }

    pub(super) fn to_base(robot: &Robot, x: P3) -> P3 {
        let p = robot
            .base
            .inverse_transform_point(&Point3::new(x[0], x[1], x[2]));
        [p.x, p.y, p.z]
    }

    pub(super) fn to_world(robot: &Robot, x: P3) -> P3 {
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

    /// Relaxes `robot`'s schema from `q` upright as `r` says (its goal and path in the world).
    pub(super) fn relax(&self, robot: &Robot, q: &[f64], r: Relax<'_>) -> Result<Moved> {
        let mut fields = self.fields(robot, r.goal, r.joint_field())?;
        if let Some(p) = r.path {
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
        let twin = &robot.twin;
        kinematic::relax_judged(&twin.body, &twin.truth, &fields, q, r.steps, "tcp", |x| {
            Self::to_world(robot, x)
        })
    }

    /// Imagines a reach and makes it: `None` when imagination says it cannot be done.
    pub(super) fn reach(&self, robot: &Robot, q: &[f64], r: Relax<'_>) -> Result<Option<Moved>> {
        match self.imagine_reach(robot, q, r.goal)? {
            Some(qg) => Ok(Some(self.relax(robot, q, r.toward(qg))?)),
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

/// The inserter as the stages drive it: its links schema imagines and relaxes it upright, the
/// exact chain gives the true TCP. The inserter's base frame is the world.
pub(super) struct TcpArm<'c>(pub(super) &'c PairCell);

impl Inserter for TcpArm<'_> {
    fn start(&self) -> &[f64] {
        &self.0.inserter.start
    }
    fn names(&self) -> &InserterNames {
        &InserterNames {
            label: INSERTER,
            who: "the inserter",
            gripper: "TCP",
            hand_frame: "tcp",
        }
    }
    fn body(&self) -> &PmpNetwork {
        &self.0.inserter.twin.body
    }
    fn imagine(&self, q: &[f64], goal: P3) -> Result<Option<Vec<f64>>> {
        self.0.imagine_reach(&self.0.inserter, q, goal)
    }
    fn relax(&self, q: &[f64], r: Relax<'_>) -> Result<Moved> {
        self.0.relax(&self.0.inserter, q, r)
    }
    fn hand_pose(&self, q: &[f64]) -> Result<Isometry3<f64>> {
        self.0.tcp_pose(q)
    }
    fn rig(&self, grasp_mm: P3) -> AlignRig<'_> {
        AlignRig {
            body: &self.0.inserter.twin.body,
            hand: &self.0.hand,
            grasp_mm,
            upright: Some(self.0.upright.clone()),
        }
    }
}

impl AssemblyCell for PairCell {
    fn cell(&self) -> CellRef<'_> {
        CellRef::Pair(self)
    }
}

/// The stages' arms in the two-arm cell, and how they run: the hole's reach is checked along
/// the path, once the fuse is lifted.
pub(super) fn arms(cell: &PairCell) -> (TcpArm<'_>, schedule::Pusher<'_>, CellPlan) {
    let plan = CellPlan {
        hole_checked_before_lift: false,
    };
    (TcpArm(cell), schedule::Pusher::new(cell), plan)
}

/// Imagines the assembly of `scene` in the two-arm cell from one look (seeded by `seed`, as
/// [`super::run`]'s first look): the pick, the push and the pusher's waypoints, the path over the box.
pub fn imagine_plan(
    cell: &PairCell,
    scene: &Scene,
    seed: u64,
    p: &AssemblyParams,
) -> Result<ImaginedPlan> {
    let mut eye = kinematic::seeded_eye(scene, seed)?;
    let (ins, pus) = (&cell.inserter, &cell.pusher);
    let seen_fuse = eye.see(scene.fuse_center());
    let seen_hole = eye.see(scene.hole());
    let pick = cell.imagine_reach(ins, &ins.start, up(seen_fuse, p.grasp_height_mm + 60.0))?;
    let mut plan = ImaginedPlan::new(pick.is_some());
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
    plan.bump_mm =
        kinematic::imagined_bump(scene, hole, up(seen_fuse, p.grasp_height_mm + 40.0), p)?;
    Ok(plan.decided())
}
