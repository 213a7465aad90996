//! The fuse-box assembly on the iCub (SPEC §6, the paper's §3.2) as a planned sequence, every
//! step imagined on the body schema before it runs, judged on the true body and the true
//! objects:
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

use nalgebra::{Isometry3, Point3};

use super::{
    AssemblyOutcome, AssemblyParams, Failure, Grasp, ImaginedPlan, Stage, Step, StepMotion,
    carry_params, judge_insertion, seen_obstacles, shift_shape, to_mm,
};
use crate::body::Body;
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model};
use crate::pmp::preset::{self, Arms, ArmsAdmittance, Knowledge, Twin};
use crate::pmp::*;
use crate::tasks::align::{AlignParams, AlignRig};
use crate::tasks::avoid;
use crate::tasks::geometry::{P3, Shape, dist};
use crate::tasks::known;
use crate::tasks::perception::Eye;
use crate::tasks::scene::Scene;

/// Each relaxation lasts this long on a trial's timeline (s), and each perception loop's move.
const MOVE_S: f64 = 1.0;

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

/// A relaxation's end: the final posture, the model residual, the true palm path and the
/// postures along it.
type Moved = (Vec<f64>, f64, Vec<P3>, Vec<Vec<f64>>);

/// Relaxes `twin.body` from `q` to `goal` for `point` along `path` (imagined), returning the
/// final posture, the model residual, the true palm path and the postures along it.
fn move_along(
    twin: &Twin,
    point: &str,
    q: &[f64],
    goal: P3,
    path: Option<&VirtualPath>,
    joint: &JointField,
    steps: usize,
) -> Result<Moved> {
    let mut a = Attractor::new(&twin.body, point, goal, Stiffness::Isotropic(1.0))?;
    if let Some(p) = path {
        a = a.along(p.clone())?;
    }
    let fields = Fields {
        attractors: vec![a],
        joint: joint.clone(),
    };
    let mut r = Relaxation::new(&twin.body);
    let mut tr = Trajectory::default();
    let params = RelaxParams {
        steps,
        ..Default::default()
    };
    let s = r.relax(&fields, q, &params, Some(&mut tr))?;
    let pt = twin.truth.point_index(point)?;
    let mut ws = twin.truth.workspace();
    let mut truth = Vec::with_capacity(tr.len());
    for i in 0..tr.len() {
        twin.truth.positions(&mut ws, tr.q_at(i))?;
        truth.push([ws.x[3 * pt], ws.x[3 * pt + 1], ws.x[3 * pt + 2]]);
    }
    let postures = (0..tr.len()).map(|i| tr.q_at(i).to_vec()).collect();
    Ok((r.posture().to_vec(), s.residual_mm, truth, postures))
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
    let fields = Fields {
        attractors: vec![Attractor::new(
            &twin.body,
            point,
            goal,
            Stiffness::Isotropic(1.0),
        )?],
        joint: JointField::default(),
    };
    let mut r = Relaxation::new(&twin.body);
    let mut best = Vec::new();
    let (s, _, _) =
        r.relax_with_restarts(&fields, q, &RelaxParams::default(), restarts, &mut best)?;
    Ok((s.verdict == Verdict::Reached).then(|| r.posture().to_vec()))
}

fn palm_pose(hand: &Chain, q: &[f64]) -> Result<Isometry3<f64>> {
    let mut ws = hand.workspace();
    let mut pose = [Isometry3::identity()];
    hand.poses(&mut ws, q, &mut pose)?;
    Ok(pose[0])
}

/// Runs the assembly once on `scene`, with perception seeded by `seed`.
pub fn run(cell: &Cell, scene: &Scene, seed: u64, p: &AssemblyParams) -> Result<AssemblyOutcome> {
    scene.validate()?;
    let mut eye = Eye::new(&scene.perception, scene.view_center(), seed)?;
    run_seen(cell, scene, &mut eye, scene.perception.noise_mm, p)
}

/// [`run`] seen by a given eye of noise `noise` mm per axis (a camera kept across trials).
pub fn run_seen(
    cell: &Cell,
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
    let up = |x: P3, h: f64| [x[0], x[1], x[2] + h];
    let right = &cell.right;
    let mut q = cell.right_start.clone();
    let fuse = scene.fuse_center();
    let grasp_point = up(fuse, p.grasp_height_mm);

    // 1. Pick: above the seen fuse, then the hand–fuse loop.
    let seen_fuse = eye.see(fuse);
    let above = up(seen_fuse, p.grasp_height_mm + 60.0);
    let ok = imagine(
        right,
        "r_palm",
        &q,
        above,
        &cell.right_restarts,
        &cell.right_known,
    )?;
    let Some(q_above) = ok else {
        return fail(
            out,
            Stage::Imagination,
            "the fuse is out of the right hand's reach",
        );
    };
    const RIGHT: &str = "right arm + torso";
    let right_motion = |start: f64| StepMotion::new(0, RIGHT, &right.body.joints, start);
    let (q1, _, path, qs) = move_along(
        right,
        "r_palm",
        &q,
        above,
        None,
        &JointField {
            rest: Some(RestPosture {
                posture: q_above,
                gain: 0.01,
            }),
            ..Default::default()
        },
        60,
    )?;
    let mut motion = right_motion(0.0);
    motion.segment(&qs, MOVE_S);
    let mut clock = motion.end_s();
    out.steps.push(Step {
        name: "reach above the fuse".into(),
        palm_path: path,
        motion,
    });
    q = q1;
    let pick = AlignRig {
        body: &right.body,
        hand: &cell.right_hand,
        grasp_mm: [0.0; 3],
        upright: None,
    };
    let a = pick.align(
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
    q = a.q.clone();
    out.hand_sightings = a.sightings();
    let mut motion = right_motion(clock);
    motion.segment(&a.postures, loops_s(&a.postures));
    clock = motion.end_s();
    out.steps.push(Step {
        name: "close in on the fuse (hand–fuse loop)".into(),
        palm_path: a.loops.iter().map(|l| l.true_fuse).collect(),
        motion,
    });
    let pose = palm_pose(&cell.right_hand, &q)?;
    let palm = to_mm(pose * Point3::origin());
    out.grasp_error_mm = dist(palm, grasp_point);
    out.pick = out.grasp_error_mm <= p.grasp_tolerance_mm;
    if !out.pick {
        return fail(out, Stage::Pick, "the hand missed the fuse");
    }
    // The fuse now hangs where the hand truly holds it, fixed in the palm frame.
    let grasp_local =
        pose.inverse_transform_point(&Point3::new(fuse[0] * 1e-3, fuse[1] * 1e-3, fuse[2] * 1e-3));
    let grasp_mm = [
        grasp_local.x * 1e3,
        grasp_local.y * 1e3,
        grasp_local.z * 1e3,
    ];
    out.grasp = Some(Grasp {
        at_s: clock,
        hand: "r_palm".into(),
        fuse_in_hand_mm: grasp_mm,
    });

    // 2. Can the right hand bring the fuse over the seen hole? Else push the box.
    let mut scene = scene.clone();
    let mut seen_hole = eye.see(scene.hole());
    let hang = p.grasp_height_mm;
    let over = |h: P3| up(h, p.approach_mm + hang);
    // Push, look again, and push again while imagination still says it is out of reach.
    let mut pushes = 0;
    while imagine(
        right,
        "r_palm",
        &q,
        over(seen_hole),
        &cell.right_restarts,
        &cell.right_known,
    )?
    .is_none()
    {
        pushes += 1;
        if pushes > p.max_pushes {
            return fail(
                out,
                Stage::Imagination,
                "the box is still out of reach after the pushes",
            );
        }
        let dir = [0.0, 1.0, 0.0];
        let shift = smallest_push(cell, &q, seen_hole, p, 20.0)?;
        let Some(shift) = shift else {
            return fail(
                out,
                Stage::Imagination,
                "no push brings the box into the right hand's reach",
            );
        };
        // The left palm at the box's far side, mid-height, then along the push.
        let b = scene.fuse_box.clone();
        let (pre, end) = push_points(&scene, seen_hole, shift, p);
        let mut ql = left_start(cell, &q);
        for (goal, name) in [(pre, "left hand behind the box"), (end, "push the box")] {
            let Some((left, q_goal)) = imagine_left(cell, &ql, goal)? else {
                return fail(
                    out,
                    Stage::Imagination,
                    &format!("{name}: out of the left hand's reach"),
                );
            };
            let (q2, _, path, qs) = move_along(
                left,
                "l_palm",
                &ql,
                goal,
                None,
                &JointField {
                    rest: Some(RestPosture {
                        posture: q_goal,
                        gain: 0.01,
                    }),
                    ..Default::default()
                },
                60,
            )?;
            ql = q2;
            // The torso is shared: where the push left it, the right arm (and the fuse) is.
            for (k, j) in left.body.joints.iter().enumerate() {
                if let Ok(i) = right.body.joint_index(j) {
                    q[i] = ql[k];
                }
            }
            if name == "push the box" {
                // The box moves where the true palm's front pushes its near face.
                let face = scene.fuse_box.position_mm[1] - 0.5 * b.size_mm[1];
                let reach = path
                    .iter()
                    .map(|x| x[1] + p.hand_radius_mm)
                    .fold(f64::MIN, f64::max);
                let moved = (reach - face).max(0.0);
                scene.fuse_box.position_mm[1] += moved * dir[1];
                out.push_mm += moved;
                out.box_end_mm = Some(scene.fuse_box.position_mm);
            }
            let recruited = std::ptr::eq(left, &cell.left_torso);
            let arm = if recruited {
                "left arm + torso"
            } else {
                "left arm"
            };
            let mut motion = StepMotion::new(0, arm, &left.body.joints, clock);
            motion.segment(&qs, MOVE_S);
            clock = motion.end_s();
            out.torso_recruited |= recruited;
            out.steps.push(Step {
                name: if recruited {
                    format!("{name} (torso recruited)")
                } else {
                    name.into()
                },
                palm_path: path,
                motion,
            });
        }
        out.pushed = true;
        seen_hole = eye.see(scene.hole());
    }

    // 3. Transport: over the box and the obstacles, planned for the hanging fuse.
    // Everything as seen: the box where its hole is seen, each obstacle where its centre is.
    let raised = seen_obstacles(&scene, eye, seen_hole, hang);
    let mut ws = right.body.workspace();
    right.body.positions(&mut ws, &q)?;
    let hand_fm = [ws.x[0], ws.x[1], ws.x[2]];
    let goal = over(seen_hole);
    let lift = up(hand_fm, 40.0);
    let avoid_p = carry_params(&scene);
    let Some(q_goal) = imagine(
        right,
        "r_palm",
        &q,
        goal,
        &cell.right_restarts,
        &cell.right_known,
    )?
    else {
        return fail(
            out,
            Stage::Imagination,
            "the hole is out of the right hand's reach",
        );
    };
    let joint = JointField {
        rest: Some(RestPosture {
            posture: q_goal,
            gain: 0.01,
        }),
        ..Default::default()
    };
    // Lift the fuse off the table first, then the bump path.
    let (q2, _, path, qs) =
        move_along(right, "r_palm", &q, lift, None, &JointField::default(), 20)?;
    q = q2;
    let mut motion = right_motion(clock);
    motion.segment(&qs, MOVE_S);
    clock = motion.end_s();
    out.steps.push(Step {
        name: "lift the fuse".into(),
        palm_path: path,
        motion,
    });
    let plan = avoid::plan(lift, goal, &raised, &avoid_p)?;
    let Some(plan) = plan else {
        return fail(out, Stage::Path, "no path over the obstacles to the hole");
    };
    let (q2, _, path, qs) = move_along(right, "r_palm", &q, goal, Some(&plan.path), &joint, 100)?;
    q = q2;
    let mut motion = right_motion(clock);
    motion.segment(&qs, 2.0 * MOVE_S);
    clock = motion.end_s();
    out.steps.push(Step {
        name: "carry the fuse over the hole".into(),
        palm_path: path,
        motion,
    });

    // 4. Align with the loop.
    let rig = AlignRig {
        body: &right.body,
        hand: &cell.right_hand,
        grasp_mm,
        upright: None,
    };
    let a = rig.align(
        &q,
        scene.hole(),
        eye,
        noise,
        &AlignParams {
            approach_mm: [0.0, 0.0, p.approach_mm],
            ..Default::default()
        },
    )?;
    out.align_loops = a.loops.len();
    q = a.q.clone();
    let mut motion = right_motion(clock);
    motion.segment(&a.postures, loops_s(&a.postures));
    clock = motion.end_s();
    out.steps.push(Step {
        name: "align (perception loop)".into(),
        palm_path: a.loops.iter().map(|l| l.true_fuse).collect(),
        motion,
    });

    // 5. Insert: align again just above the hole (the fuse's bottom 2 mm over it), to the
    // hole's clearance, then straight down.
    let low = 0.5 * scene.fuse.height_mm + 2.0;
    let a = rig.align(
        &q,
        scene.hole(),
        eye,
        noise,
        &AlignParams {
            approach_mm: [0.0, 0.0, low],
            tolerance_mm: p.insert_tolerance_mm,
            ..Default::default()
        },
    )?;
    out.align_loops += a.loops.len();
    q = a.q.clone();
    // The step replays the second alignment, then the way down.
    let mut motion = right_motion(clock);
    motion.segment(&a.postures, loops_s(&a.postures));
    let mut ws = right.body.workspace();
    right.body.positions(&mut ws, &q)?;
    let down = [ws.x[0], ws.x[1], ws.x[2] - low];
    let (q2, _, path, qs) =
        move_along(right, "r_palm", &q, down, None, &JointField::default(), 20)?;
    q = q2;
    motion.segment(&qs, MOVE_S);
    out.steps.push(Step {
        name: "insert".into(),
        palm_path: path,
        motion,
    });
    let pose = palm_pose(&cell.right_hand, &q)?;
    judge_insertion(&mut out, &scene, &pose, grasp_mm);
    Ok(out)
}

/// How long a perception loop's moves take on the timeline: [`MOVE_S`] each.
fn loops_s(postures: &[Vec<f64>]) -> f64 {
    MOVE_S * postures.len().saturating_sub(1) as f64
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

/// Imagines the assembly of `scene` from one look (seeded by `seed`, as [`run`]'s first look).
pub fn imagine_plan(
    cell: &Cell,
    scene: &Scene,
    seed: u64,
    p: &AssemblyParams,
) -> Result<ImaginedPlan> {
    scene.validate()?;
    let mut eye = Eye::new(&scene.perception, scene.view_center(), seed)?;
    let up = |x: P3, h: f64| [x[0], x[1], x[2] + h];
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
    let mut plan = ImaginedPlan {
        pick_reachable: pick_q.is_some(),
        push_mm: None,
        push_reachable: false,
        bump_mm: None,
        feasible: false,
    };
    let Some(q) = pick_q else {
        return Ok(plan);
    };
    let over = |h: P3| up(h, p.approach_mm + p.grasp_height_mm);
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
    let h = scene.hole();
    let boxed = shift_shape(
        &scene.box_shape(),
        [
            hole[0] - h[0],
            hole[1] - h[1],
            hole[2] - h[2] + p.grasp_height_mm,
        ],
    );
    let mut obstacles: Vec<Shape> = scene
        .obstacle
        .iter()
        .map(|o| shift_shape(o, [0.0, 0.0, p.grasp_height_mm]))
        .collect();
    obstacles.push(boxed);
    let avoid_p = carry_params(scene);
    let lift = up(seen_fuse, 2.0 * p.grasp_height_mm);
    plan.bump_mm =
        avoid::plan(lift, over(hole), &obstacles, &avoid_p)?.map(|pl| pl.path.legs[0].bump_mm);
    plan.feasible = plan.pick_reachable && plan.push_reachable && plan.bump_mm.is_some();
    Ok(plan)
}
