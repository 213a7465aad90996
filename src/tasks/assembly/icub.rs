//! The fuse-box assembly on the iCub (SPEC §6, the paper's §3.2): the cell the kinematic
//! pipeline's stages run on, its right arm + torso inserting and its left hand pushing. Every
//! step is imagined on the body schema before it runs, judged on the true body and objects:
//!
//! 1. pick: the right hand goes above the seen fuse, then closes in with the perception loop on
//!    the hand and the fuse seen together (their shared bias cancels) and grasps;
//! 2. if imagination says the right hand cannot bring the fuse over the seen hole, the left hand
//!    pushes the fuse box toward the right by the smallest shift imagination accepts;
//! 3. transport: a bump path over the fuse box and the obstacles, for the fuse hanging under the
//!    palm;
//! 4. align: the pooled alignment loop brings the fuse 30 mm over the hole;
//! 5. insert: straight down.
//!
//! Success criteria: pick — the true palm within [`AssemblyParams::grasp_tolerance_mm`] of the
//! grasp point over the true fuse; insertion — the true fuse's axis within the hole's clearance
//! ((hole − fuse diameter) / 2) of the true hole's centre at the end.

use std::sync::Arc;

use nalgebra::Isometry3;

use super::kinematic::{
    self, CellPlan, Inserter, InserterNames, MOVE_S, Moved, Relax, SecondArm, Trial, stop, up,
};
use super::{
    AssemblyCell, AssemblyParams, CellRef, Failure, ImaginedPlan, Stage, Step, StepMotion,
};
use crate::body::Body;
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model};
use crate::pmp::preset::{self, Arms, ArmsAdmittance, Knowledge, Twin};
use crate::pmp::*;
use crate::tasks::align::AlignRig;
use crate::tasks::geometry::P3;
use crate::tasks::known;
use crate::tasks::scene::Scene;

/// The bodies an assembly works with.
pub struct Cell {
    /// The right arm + torso: it picks, carries and inserts the fuse.
    pub right: Twin,
    /// The left arm with the torso frozen (it only pushes).
    pub left: Twin,
    /// The left arm with the torso recruited: for a push the arm alone cannot make.
    pub left_torso: Twin,
    /// The exact right arm + torso chain with the palm: the true palm pose.
    pub right_hand: Chain,
    /// Where the right arm + torso starts each trial, and the left arm rests ([`Body::start`]).
    pub right_start: Vec<f64>,
    /// Where the left arm (torso frozen) rests before a push.
    pub left_start: Vec<f64>,
    right_restarts: Vec<Vec<f64>>,
    left_restarts: Vec<Vec<f64>>,
    left_torso_restarts: Vec<Vec<f64>>,
    /// Where each arm's schema was learnt (mm; the left by the mirror rule): imagination does
    /// not trust a goal outside it.
    right_known: Option<[f64; 6]>,
    left_known: Option<[f64; 6]>,
}

impl Cell {
    /// The cell on an iCub that is its description `model`: `knowledge` (`model`, or a schema)
    /// drives it, `model` is the truth.
    pub fn icub(model: &Arc<Model>, knowledge: &Knowledge) -> Result<Cell> {
        Cell::icub_real(model, model, knowledge)
    }

    /// The cell on a robot that is not its description: `knowledge` (the description `model`,
    /// or a schema) drives it, `truth` is the robot as it really is (the true palm, the true
    /// effect of every motion).
    pub fn icub_real(
        model: &Arc<Model>,
        truth: &Arc<Model>,
        knowledge: &Knowledge,
    ) -> Result<Cell> {
        // Each arm set as the front door builds it (networks, seeded restarts, learnt volume);
        // on a body that is not its description, the truth judging it is the real body.
        type Made = (Twin, Vec<Vec<f64>>, Option<[f64; 6]>, Vec<f64>);
        let mk = |arms, torso, seed| -> Result<Made> {
            let body = Body::of_model(model)
                .arms(arms, torso)
                .knowledge(knowledge)
                .restarts(10)
                .seed(seed)
                .build()?;
            let mut twin = body.twin().clone();
            if !Arc::ptr_eq(model, truth) {
                let pts: Vec<&str> = twin.body.points.iter().map(String::as_str).collect();
                twin.truth = preset::two_arms(
                    truth,
                    arms,
                    &Knowledge::Exact,
                    ArmsAdmittance::default(),
                    torso,
                    &pts,
                )?;
            }
            let known = body.trusted_boxes_mm()[0].1;
            let start = body.start().to_vec();
            Ok((twin, body.restart_postures().to_vec(), known, start))
        };
        let (right, right_restarts, right_known, right_start) = mk(Arms::Right, true, 3)?;
        let (left, left_restarts, left_known, left_start) = mk(Arms::Left, false, 4)?;
        let (left_torso, left_torso_restarts, _, _) = mk(Arms::Left, true, 5)?;
        let right_hand =
            Chain::named(truth.clone(), "right_arm_torso")?.with_points(&["r_palm"])?;
        let names: Vec<&str> = right_hand.joint_names().collect();
        if names
            != right
                .body
                .joints
                .iter()
                .map(String::as_str)
                .collect::<Vec<_>>()
        {
            return Err(Error::Invalid(
                "the right arm chain and its network list their joints differently".into(),
            ));
        }
        Ok(Cell {
            right_known,
            left_known,
            right_start,
            left_start,
            right_restarts,
            left_restarts,
            left_torso_restarts,
            left_torso,
            right,
            left,
            right_hand,
        })
    }
}

/// The right arm + torso as the stages drive it: the schema imagines and relaxes, the exact
/// chain gives the true palm.
pub(super) struct RightArm<'c>(&'c Cell);

impl Inserter for RightArm<'_> {
    fn start(&self) -> &[f64] {
        &self.0.right_start
    }
    fn names(&self) -> &InserterNames {
        &InserterNames {
            label: "right arm + torso",
            who: "the right hand",
            gripper: "hand",
            hand_frame: "r_palm",
        }
    }
    fn body(&self) -> &PmpNetwork {
        &self.0.right.body
    }
    fn imagine(&self, q: &[f64], goal: P3) -> Result<Option<Vec<f64>>> {
        let c = self.0;
        imagine(
            &c.right,
            "r_palm",
            q,
            goal,
            &c.right_restarts,
            &c.right_known,
        )
    }
    fn relax(&self, q: &[f64], r: Relax<'_>) -> Result<Moved> {
        move_along(&self.0.right, "r_palm", q, r)
    }
    fn hand_pose(&self, q: &[f64]) -> Result<Isometry3<f64>> {
        let hand = &self.0.right_hand;
        let mut ws = hand.workspace();
        let mut pose = [Isometry3::identity()];
        hand.poses(&mut ws, q, &mut pose)?;
        Ok(pose[0])
    }
    fn rig(&self, grasp_mm: P3) -> AlignRig<'_> {
        AlignRig {
            body: &self.0.right.body,
            hand: &self.0.right_hand,
            grasp_mm,
            upright: None,
        }
    }
}

/// Relaxes `twin.body` from `q` as `r` says for `point`, judged on the truth.
fn move_along(twin: &Twin, point: &str, q: &[f64], r: Relax<'_>) -> Result<Moved> {
    let mut a = Attractor::new(&twin.body, point, r.goal, Stiffness::Isotropic(1.0))?;
    if let Some(p) = r.path {
        a = a.along(p.clone())?;
    }
    let fields = Fields {
        attractors: vec![a],
        joint: r.joint_field(),
    };
    kinematic::relax_judged(&twin.body, &twin.truth, &fields, q, r.steps, point, |x| x)
}

/// Imagines reaching `goal` with restarts: the posture that gets there, if one does.
fn imagine(
    twin: &Twin,
    point: &str,
    q: &[f64],
    goal: P3,
    restarts: &[Vec<f64>],
    box_mm: &Option<[f64; 6]>,
) -> Result<Option<Vec<f64>>> {
    if !known::within(box_mm, goal) {
        return Ok(None);
    }
    let fields = Fields::one_attractor(&twin.body, point, goal)?;
    let mut r = Relaxation::new(&twin.body);
    let mut best = Vec::new();
    let (s, _, _) =
        r.relax_with_restarts(&fields, q, &RelaxParams::default(), restarts, &mut best)?;
    Ok((s.verdict == Verdict::Reached).then(|| r.posture().to_vec()))
}

impl AssemblyCell for Cell {
    fn cell(&self) -> CellRef<'_> {
        CellRef::Icub(self)
    }
}

/// The stages' arms in the iCub cell, and how they run: the hole's reach is checked from the
/// grasp, before the lift.
pub(super) fn arms(cell: &Cell) -> (RightArm<'_>, LeftHand<'_>, CellPlan) {
    let plan = CellPlan {
        hole_checked_before_lift: true,
    };
    (RightArm(cell), LeftHand(cell), plan)
}

/// The left hand, which pushes the box toward the right hand when imagination says the right
/// hand cannot bring the fuse over the seen hole.
pub(super) struct LeftHand<'c>(&'c Cell);

impl SecondArm for LeftHand<'_> {
    fn push_until_reachable(
        &mut self,
        t: &mut Trial<'_>,
        ins: &dyn Inserter,
    ) -> Result<Option<Failure>> {
        let cell = self.0;
        let p = t.params.clone();
        let over = |h: P3| up(h, p.approach_mm + p.grasp_height_mm);
        // Push, look again, and push again while imagination still says it is out of reach.
        let mut pushes = 0;
        while ins.imagine(&t.q, over(t.seen_hole))?.is_none() {
            pushes += 1;
            if pushes > p.max_pushes {
                return Ok(stop(
                    Stage::Imagination,
                    "the box is still out of reach after the pushes",
                ));
            }
            let Some(shift) = smallest_push(cell, &t.q, t.seen_hole, &p, 20.0)? else {
                return Ok(stop(
                    Stage::Imagination,
                    "no push brings the box into the right hand's reach",
                ));
            };
            if let Some(f) = self.push(t, shift)? {
                return Ok(Some(f));
            }
            t.out.pushed = true;
            t.seen_hole = t.eye.see(t.scene.hole());
        }
        Ok(None)
    }
}

impl LeftHand<'_> {
    /// The left palm at the box's far side, mid-height, then along a push of `shift` mm.
    fn push(&self, t: &mut Trial<'_>, shift: f64) -> Result<Option<Failure>> {
        let cell = self.0;
        let (pre, end) = push_points(&t.scene, t.seen_hole, shift, &t.params);
        let mut ql = left_start(cell, &t.q);
        for (goal, name) in [(pre, "left hand behind the box"), (end, "push the box")] {
            let Some((left, q_goal)) = imagine_left(cell, &ql, goal)? else {
                return Ok(stop(
                    Stage::Imagination,
                    format!("{name}: out of the left hand's reach"),
                ));
            };
            let m = move_along(left, "l_palm", &ql, Relax::to(goal, 60).toward(q_goal))?;
            ql = m.q.clone();
            // The torso is shared: where the push left it, the right arm (and the fuse) is.
            for (k, j) in left.body.joints.iter().enumerate() {
                if let Ok(i) = cell.right.body.joint_index(j) {
                    t.q[i] = ql[k];
                }
            }
            if name == "push the box" {
                push_box(t, &m.true_hand);
            }
            let recruited = std::ptr::eq(left, &cell.left_torso);
            let arm = if recruited {
                "left arm + torso"
            } else {
                "left arm"
            };
            let mut motion = StepMotion::new(0, arm, &left.body.joints, t.clock_s);
            motion.segment(&m.path, MOVE_S);
            t.clock_s = motion.end_s();
            t.out.torso_recruited |= recruited;
            t.out.steps.push(Step {
                name: if recruited {
                    format!("{name} (torso recruited)")
                } else {
                    name.into()
                },
                palm_path: m.true_hand,
                motion,
            });
        }
        Ok(None)
    }
}

/// The box moves where the true palm's front (along `path`) pushes its near face, toward the
/// right.
fn push_box(t: &mut Trial<'_>, path: &[P3]) {
    let b = &mut t.scene.fuse_box;
    let face = b.position_mm[1] - 0.5 * b.size_mm[1];
    let reach = path
        .iter()
        .map(|x| x[1] + t.params.hand_radius_mm)
        .fold(f64::MIN, f64::max);
    let moved = (reach - face).max(0.0);
    b.position_mm[1] += moved;
    t.out.push_mm += moved;
    t.out.box_end_mm = Some(b.position_mm);
}

/// The smallest shift toward the right (from `from_mm` in 20 mm steps, up to the largest push
/// allowed) that brings the fuse, held in the right hand at posture `q`, over the hole seen at
/// `seen_hole`, imagined.
fn smallest_push(
    cell: &Cell,
    q: &[f64],
    seen_hole: P3,
    p: &AssemblyParams,
    from_mm: f64,
) -> Result<Option<f64>> {
    let mut s = from_mm;
    while s <= p.max_push_mm {
        let over = [
            seen_hole[0],
            seen_hole[1] + s,
            seen_hole[2] + p.approach_mm + p.grasp_height_mm,
        ];
        if imagine(
            &cell.right,
            "r_palm",
            q,
            over,
            &cell.right_restarts,
            &cell.right_known,
        )?
        .is_some()
        {
            return Ok(Some(s));
        }
        s += 20.0;
    }
    Ok(None)
}

/// Imagines the left palm reaching `goal` from `ql`: the arm alone (the torso frozen where the
/// right arm holds it), else with the torso recruited. The body that gets there and its posture.
fn imagine_left<'c>(cell: &'c Cell, ql: &[f64], goal: P3) -> Result<Option<(&'c Twin, Vec<f64>)>> {
    for (twin, restarts) in [
        (&cell.left, &cell.left_restarts),
        (&cell.left_torso, &cell.left_torso_restarts),
    ] {
        if let Some(q) = imagine(twin, "l_palm", ql, goal, restarts, &cell.left_known)? {
            return Ok(Some((twin, q)));
        }
    }
    Ok(None)
}

/// The left arm's start: its rest posture, with the shared torso (frozen for the push) where
/// the right arm's posture `q` holds it.
fn left_start(cell: &Cell, q: &[f64]) -> Vec<f64> {
    let mut ql = cell.left_start.clone();
    for (k, j) in cell.left.body.joints.iter().enumerate() {
        if let Ok(i) = cell.right.body.joint_index(j) {
            ql[k] = q[i];
        }
    }
    ql
}

/// Where the left palm goes to push the box (seen through its hole) by `shift` mm toward the
/// right: first above and behind the far side, then along the push, at mid-height.
fn push_points(scene: &Scene, seen_hole: P3, shift: f64, p: &AssemblyParams) -> (P3, P3) {
    let b = &scene.fuse_box;
    let contact = [
        seen_hole[0],
        seen_hole[1] - 0.5 * b.size_mm[1] - p.hand_radius_mm,
        scene.table_z_mm + 0.5 * b.size_mm[2] + 10.0,
    ];
    let pre = [contact[0], contact[1] - 15.0, contact[2] + 40.0];
    (pre, [contact[0], contact[1] + shift, contact[2]])
}

/// Imagines the assembly of `scene` from one look (seeded by `seed`, as [`super::run`]'s first look).
pub fn imagine_plan(
    cell: &Cell,
    scene: &Scene,
    seed: u64,
    p: &AssemblyParams,
) -> Result<ImaginedPlan> {
    let mut eye = kinematic::seeded_eye(scene, seed)?;
    let right = &cell.right;
    let q = cell.right_start.clone();
    let seen_fuse = eye.see(scene.fuse_center());
    let seen_hole = eye.see(scene.hole());
    let pick_q = imagine(
        right,
        "r_palm",
        &q,
        up(seen_fuse, p.grasp_height_mm),
        &cell.right_restarts,
        &cell.right_known,
    )?;
    let mut plan = ImaginedPlan::new(pick_q.is_some());
    let Some(q) = pick_q else {
        return Ok(plan);
    };
    plan.push_mm = smallest_push(cell, &q, seen_hole, p, 0.0)?;
    let Some(push) = plan.push_mm else {
        return Ok(plan);
    };
    plan.push_reachable = push == 0.0 || {
        let mut ql = left_start(cell, &q);
        let (pre, end) = push_points(scene, seen_hole, push, p);
        let mut ok = true;
        for g in [pre, end] {
            match imagine_left(cell, &ql, g)? {
                Some((_, qg)) => ql = qg,
                None => ok = false,
            }
        }
        ok
    };
    let hole = [seen_hole[0], seen_hole[1] + push, seen_hole[2]];
    let lift = up(seen_fuse, 2.0 * p.grasp_height_mm);
    plan.bump_mm = kinematic::imagined_bump(scene, hole, lift, p)?;
    Ok(plan.decided())
}
