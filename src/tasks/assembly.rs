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
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::align::{AlignParams, AlignRig};
use super::avoid::{self, AvoidParams};
use super::geometry::{P3, Shape, dist};
use super::known;
use super::perception::Eye;
use super::scene::Scene;
use crate::error::{Error, Result};
use crate::kinematics::{Chain, Model};
use crate::pmp::preset::{self, Arms, IcubAdmittance, Knowledge, Twin};
use crate::pmp::*;

/// How the assembly runs.
#[derive(Debug, Clone, PartialEq)]
pub struct AssemblyParams {
    /// The palm this far above the fuse's centre holds it (mm).
    pub grasp_height_mm: f64,
    /// Pick succeeds with the true palm this close to the grasp point (mm).
    pub grasp_tolerance_mm: f64,
    /// The fuse is aligned this far above the hole before insertion (mm).
    pub approach_mm: f64,
    /// Largest push imagination may choose (mm).
    pub max_push_mm: f64,
    /// Pushes tried before giving up (each one seen and imagined again).
    pub max_pushes: usize,
    /// Insertion: a second alignment just above the hole, to this tolerance (mm), then down.
    pub insert_tolerance_mm: f64,
    pub hand_radius_mm: f64,
    /// Imagined restarts for the reachability checks.
    pub restarts: usize,
}

impl Default for AssemblyParams {
    fn default() -> Self {
        AssemblyParams {
            grasp_height_mm: 40.0,
            grasp_tolerance_mm: 8.0,
            approach_mm: 30.0,
            max_push_mm: 240.0,
            max_pushes: 3,
            insert_tolerance_mm: 4.0,
            hand_radius_mm: 25.0,
            restarts: 10,
        }
    }
}

/// The bodies an assembly works with.
pub struct Cell {
    pub right: Twin,
    /// The left arm with the torso frozen (it only pushes).
    pub left: Twin,
    /// The left arm with the torso recruited: for a push the arm alone cannot make.
    pub left_torso: Twin,
    /// The exact right arm + torso chain with the palm: the true palm pose.
    pub right_hand: Chain,
    right_restarts: Vec<Vec<f64>>,
    left_restarts: Vec<Vec<f64>>,
    left_torso_restarts: Vec<Vec<f64>>,
    /// Where each arm's schema was learnt (mm; the left by the mirror rule): imagination does
    /// not trust a goal outside it.
    right_known: Option<[f64; 6]>,
    left_known: Option<[f64; 6]>,
}

impl Cell {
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
        let mk = |arms, torso| -> Result<Twin> {
            let mut twin = preset::icub_twin(
                model,
                arms,
                knowledge,
                IcubAdmittance::default(),
                torso,
                &[],
            )?;
            if !Arc::ptr_eq(model, truth) {
                let pts: Vec<&str> = twin.body.points.iter().map(String::as_str).collect();
                twin.truth = preset::icub(
                    truth,
                    arms,
                    &Knowledge::Exact,
                    IcubAdmittance::default(),
                    torso,
                    &pts,
                )?;
            }
            Ok(twin)
        };
        let right = mk(Arms::Right, true)?;
        let left = mk(Arms::Left, false)?;
        let left_torso = mk(Arms::Left, true)?;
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
        let (right_known, left_known) = known::icub_arms(knowledge);
        Ok(Cell {
            right_known,
            left_known,
            right_restarts: right.body.random_postures(10, 3),
            left_restarts: left.body.random_postures(10, 4),
            left_torso_restarts: left_torso.body.random_postures(10, 5),
            left_torso,
            right,
            left,
            right_hand,
        })
    }
}

/// One step of a trial, for the report and the plots.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub name: String,
    /// The true palm path of the arm that moved (mm).
    pub palm_path: Vec<P3>,
}

/// A trial's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct AssemblyOutcome {
    pub pick: bool,
    pub pushed: bool,
    /// The shift the box got (mm).
    pub push_mm: f64,
    pub insertion: bool,
    /// True palm distance to the grasp point at the grasp (mm).
    pub grasp_error_mm: f64,
    /// True horizontal distance of the fuse's axis from the hole's centre at the end (mm).
    pub insertion_error_mm: f64,
    pub align_loops: usize,
    /// Why the trial stopped early, if it did.
    pub failure: Option<String>,
    pub steps: Vec<Step>,
    /// The two arms of an industrial cell: their schedule and closest approach.
    pub arms: Option<super::arm_pair::ArmsOutcome>,
    /// What the eye saw of the hand itself, with the posture of each look (the iCub's
    /// hand–fuse loop): observations for a body schema that follows the body.
    pub hand_sightings: Vec<(Vec<f64>, P3)>,
    /// Postures each arm of a two-arm cell passed through (ten along each motion and its end):
    /// where the camera can look at its links.
    pub inserter_postures: Vec<Vec<f64>>,
    pub pusher_postures: Vec<Vec<f64>>,
}

impl AssemblyOutcome {
    /// Nothing done yet.
    pub fn empty() -> AssemblyOutcome {
        AssemblyOutcome {
            pick: false,
            pushed: false,
            push_mm: 0.0,
            insertion: false,
            grasp_error_mm: f64::NAN,
            insertion_error_mm: f64::NAN,
            align_loops: 0,
            failure: None,
            steps: Vec::new(),
            hand_sightings: Vec::new(),
            inserter_postures: Vec::new(),
            pusher_postures: Vec::new(),
            arms: None,
        }
    }
}

/// Relaxes `twin.body` from `q` to `goal` for `point` along `path` (imagined), returning the
/// final posture, the model residual and the true palm path.
fn move_along(
    twin: &Twin,
    point: &str,
    q: &[f64],
    goal: P3,
    path: Option<&VirtualPath>,
    joint: &JointField,
    steps: usize,
) -> Result<(Vec<f64>, f64, Vec<P3>)> {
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
    Ok((r.posture().to_vec(), s.residual_mm, truth))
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

fn to_mm(p: Point3<f64>) -> P3 {
    [p.x * 1e3, p.y * 1e3, p.z * 1e3]
}

/// A random layout of `scene` (fuse and box positions drawn from its ranges), seeded.
pub fn random_layout(scene: &Scene, seed: u64) -> Result<Scene> {
    let l = scene.layouts.as_ref().ok_or_else(|| {
        Error::Invalid(format!(
            "scene '{}' has no [layouts] ranges to draw random layouts from",
            scene.name
        ))
    })?;
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let u = |r: &mut ChaCha8Rng, a: [f64; 2]| {
        if a[1] > a[0] {
            r.random_range(a[0]..a[1])
        } else {
            a[0]
        }
    };
    let mut s = scene.clone();
    for _ in 0..10_000 {
        s.fuse.position_mm = [u(&mut r, l.fuse_x_mm), u(&mut r, l.fuse_y_mm)];
        s.fuse_box.position_mm = [u(&mut r, l.box_x_mm), u(&mut r, l.box_y_mm)];
        let d = ((s.fuse.position_mm[0] - s.fuse_box.position_mm[0]).powi(2)
            + (s.fuse.position_mm[1] - s.fuse_box.position_mm[1]).powi(2))
        .sqrt();
        if d >= l.min_separation_mm {
            return Ok(s);
        }
    }
    Err(Error::Invalid(format!(
        "scene '{}': no layout keeps the fuse {} mm from the box",
        scene.name, l.min_separation_mm
    )))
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
    let fail = |mut o: AssemblyOutcome, why: &str| {
        o.failure = Some(why.to_string());
        Ok(o)
    };
    let up = |x: P3, h: f64| [x[0], x[1], x[2] + h];
    let right = &cell.right;
    let mut q = preset::icub_start(&right.body);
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
            "imagination: the fuse is out of the right hand's reach",
        );
    };
    let (q1, _, path) = move_along(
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
    out.steps.push(Step {
        name: "reach above the fuse".into(),
        palm_path: path,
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
    out.steps.push(Step {
        name: "close in on the fuse (hand–fuse loop)".into(),
        palm_path: a.loops.iter().map(|l| l.true_fuse).collect(),
    });
    let pose = palm_pose(&cell.right_hand, &q)?;
    let palm = to_mm(pose * Point3::origin());
    out.grasp_error_mm = dist(palm, grasp_point);
    out.pick = out.grasp_error_mm <= p.grasp_tolerance_mm;
    if !out.pick {
        return fail(out, "pick: the hand missed the fuse");
    }
    // The fuse now hangs where the hand truly holds it, fixed in the palm frame.
    let grasp_local =
        pose.inverse_transform_point(&Point3::new(fuse[0] * 1e-3, fuse[1] * 1e-3, fuse[2] * 1e-3));
    let grasp_mm = [
        grasp_local.x * 1e3,
        grasp_local.y * 1e3,
        grasp_local.z * 1e3,
    ];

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
                "imagination: the box is still out of reach after the pushes",
            );
        }
        let dir = [0.0, 1.0, 0.0];
        let shift = smallest_push(cell, &q, seen_hole, p, 20.0)?;
        let Some(shift) = shift else {
            return fail(
                out,
                "imagination: no push brings the box into the right hand's reach",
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
                    &format!("imagination: {name}: out of the left hand's reach"),
                );
            };
            let (q2, _, path) = move_along(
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
            }
            let recruited = std::ptr::eq(left, &cell.left_torso);
            out.steps.push(Step {
                name: if recruited {
                    format!("{name} (torso recruited)")
                } else {
                    name.into()
                },
                palm_path: path,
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
            "imagination: the hole is out of the right hand's reach",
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
    let (q2, _, path) = move_along(right, "r_palm", &q, lift, None, &JointField::default(), 20)?;
    q = q2;
    out.steps.push(Step {
        name: "lift the fuse".into(),
        palm_path: path,
    });
    let plan = avoid::plan(lift, goal, &raised, &avoid_p)?;
    let Some(plan) = plan else {
        return fail(out, "no path over the obstacles to the hole");
    };
    let (q2, _, path) = move_along(right, "r_palm", &q, goal, Some(&plan.path), &joint, 100)?;
    q = q2;
    out.steps.push(Step {
        name: "carry the fuse over the hole".into(),
        palm_path: path,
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
    out.steps.push(Step {
        name: "align (perception loop)".into(),
        palm_path: a.loops.iter().map(|l| l.true_fuse).collect(),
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
    let mut ws = right.body.workspace();
    right.body.positions(&mut ws, &q)?;
    let down = [ws.x[0], ws.x[1], ws.x[2] - low];
    let (q2, _, path) = move_along(right, "r_palm", &q, down, None, &JointField::default(), 20)?;
    q = q2;
    out.steps.push(Step {
        name: "insert".into(),
        palm_path: path,
    });
    let pose = palm_pose(&cell.right_hand, &q)?;
    judge_insertion(&mut out, &scene, &pose, grasp_mm);
    Ok(out)
}

/// The obstacles and the fuse box as seen (each shifted by where its centre, or the box's hole,
/// is seen), raised by `hang_mm`: what the point holding a fuse that hangs that far below it
/// must carry it over.
pub(crate) fn seen_obstacles(
    scene: &Scene,
    eye: &mut Eye,
    seen_hole: P3,
    hang_mm: f64,
) -> Vec<Shape> {
    let mut obstacles: Vec<Shape> = Vec::new();
    for o in &scene.obstacle {
        let c = o.center();
        let seen = eye.see(c);
        obstacles.push(shift_shape(
            o,
            [seen[0] - c[0], seen[1] - c[1], seen[2] - c[2]],
        ));
    }
    let h = scene.hole();
    obstacles.push(shift_shape(
        &scene.box_shape(),
        [
            seen_hole[0] - h[0],
            seen_hole[1] - h[1],
            seen_hole[2] - h[2],
        ],
    ));
    obstacles
        .iter()
        .map(|o| shift_shape(o, [0.0, 0.0, hang_mm]))
        .collect()
}

/// The carry's path parameters: the carried fuse, as a sphere of its half height, keeps a 10 mm
/// margin.
pub(crate) fn carry_params(scene: &Scene) -> AvoidParams {
    AvoidParams {
        hand_radius_mm: 0.5 * scene.fuse.height_mm,
        margin_mm: 10.0,
        ..Default::default()
    }
}

/// Judges the insertion: the true fuse (held at `grasp_mm` in the hand frame `pose`) within the
/// hole's clearance of the true hole's centre.
pub(crate) fn judge_insertion(
    out: &mut AssemblyOutcome,
    scene: &Scene,
    pose: &Isometry3<f64>,
    grasp_mm: P3,
) {
    let fuse_now =
        to_mm(pose * Point3::new(grasp_mm[0] * 1e-3, grasp_mm[1] * 1e-3, grasp_mm[2] * 1e-3));
    let hole = scene.hole();
    out.insertion_error_mm =
        ((fuse_now[0] - hole[0]).powi(2) + (fuse_now[1] - hole[1]).powi(2)).sqrt();
    let clearance = 0.5 * (scene.fuse_box.hole_diameter_mm - scene.fuse.diameter_mm);
    out.insertion = out.insertion_error_mm <= clearance;
    if !out.insertion {
        out.failure = Some(format!(
            "insertion: the fuse is {:.1} mm off the hole's centre (clearance {clearance:.1} mm)",
            out.insertion_error_mm
        ));
    }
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
    let mut ql = preset::icub_start(&cell.left.body);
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

/// The shape moved by `d` (mm).
pub(crate) fn shift_shape(s: &Shape, d: P3) -> Shape {
    let m = |p: P3| [p[0] + d[0], p[1] + d[1], p[2] + d[2]];
    match s.clone() {
        Shape::Box { center_mm, size_mm } => Shape::Box {
            center_mm: m(center_mm),
            size_mm,
        },
        Shape::Sphere {
            center_mm,
            radius_mm,
        } => Shape::Sphere {
            center_mm: m(center_mm),
            radius_mm,
        },
        Shape::Cylinder {
            base_mm,
            radius_mm,
            height_mm,
        } => Shape::Cylinder {
            base_mm: m(base_mm),
            radius_mm,
            height_mm,
        },
    }
}

/// The plan imagination makes before anything moves: every decision of [`run`] taken on the
/// body schema from one look at the scene, with no motion and no truth.
#[derive(Debug, Clone, PartialEq)]
pub struct ImaginedPlan {
    /// The right hand reaches above the seen fuse.
    pub pick_reachable: bool,
    /// The push the box needs (mm): 0 when the hole is already in reach; `None` when no push up
    /// to the largest allowed brings it there.
    pub push_mm: Option<f64>,
    /// The left hand reaches the far side of the box for that push.
    pub push_reachable: bool,
    /// Height of the bump over the box (mm; 0 straight); `None` when no path clears it.
    pub bump_mm: Option<f64>,
    /// Every step is feasible: imagination predicts success.
    pub feasible: bool,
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
    let q = preset::icub_start(&right.body);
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

/// The cell a scene describes, ready to run: the iCub (right hand inserts, left pushes) or two
/// industrial arms (one inserts, one pushes).
pub enum Workcell {
    Icub(Box<Cell>),
    Pair(Box<super::arm_pair::PairCell>),
}

impl Workcell {
    /// The cell of `scene` with `schema` (default: the shipped chain schema of its robot: the
    /// iCub's right arm + torso, or the TX90L links).
    pub fn for_scene(scene: &Scene, schema: Option<&crate::schema::Schema>) -> Result<Workcell> {
        scene.validate()?;
        let model = crate::kinematics::builtin::load(&scene.robot)?;
        let shipped_name = crate::schema::shipped::default_for(&scene.robot).ok_or_else(|| {
            Error::Invalid(format!(
                "scene '{}': robot '{}' has no shipped schema; give one",
                scene.name, scene.robot
            ))
        })?;
        let own;
        let schema = match schema {
            Some(s) => s,
            None => {
                own = crate::schema::shipped::load(shipped_name)?;
                &own
            }
        };
        if schema.meta.robot != scene.robot {
            return Err(Error::Invalid(format!(
                "scene '{}' is for robot '{}' but the schema was learnt on '{}'",
                scene.name, scene.robot, schema.meta.robot
            )));
        }
        Ok(match scene.pusher {
            None => Workcell::Icub(Box::new(Cell::icub(
                &model,
                &Knowledge::Schema(Box::new(schema.clone())),
            )?)),
            Some(_) => Workcell::Pair(Box::new(super::arm_pair::PairCell::staubli(
                &model, schema, scene,
            )?)),
        })
    }

    /// The assembly's defaults for this cell.
    pub fn params(&self) -> AssemblyParams {
        match self {
            Workcell::Icub(_) => AssemblyParams::default(),
            Workcell::Pair(_) => super::arm_pair::params(),
        }
    }

    pub fn run(&self, scene: &Scene, seed: u64, p: &AssemblyParams) -> Result<AssemblyOutcome> {
        match self {
            Workcell::Icub(c) => run(c, scene, seed, p),
            Workcell::Pair(c) => super::arm_pair::run(c, scene, seed, p),
        }
    }

    pub fn imagine_plan(
        &self,
        scene: &Scene,
        seed: u64,
        p: &AssemblyParams,
    ) -> Result<ImaginedPlan> {
        match self {
            Workcell::Icub(c) => imagine_plan(c, scene, seed, p),
            Workcell::Pair(c) => super::arm_pair::imagine_plan(c, scene, seed, p),
        }
    }
}

/// One trial of [`run_trials`]: its scene (a random layout of the scene's ranges, or the scene
/// as written), what happened, and what imagination predicted beforehand.
pub struct Trial {
    pub index: usize,
    pub scene: Scene,
    pub outcome: AssemblyOutcome,
    pub plan: ImaginedPlan,
}

/// Runs `trials` trials on all cores, in batches, and hands each to `each` in trial order as
/// its batch ends: the results stream out, and memory holds one batch whatever the count.
/// With more than one trial and layout ranges in the scene, trial `i` has its own random
/// layout (seeded from `seed` and `i`, so a run is the same however it is batched). `done` is
/// called as each trial ends (a progress bar).
pub fn run_trials(
    scene: &Scene,
    cell: &Workcell,
    params: &AssemblyParams,
    trials: usize,
    seed: u64,
    each: &mut dyn FnMut(Trial) -> Result<()>,
    done: &(dyn Fn() + Sync),
) -> Result<()> {
    use rayon::prelude::*;
    let random = trials > 1 && scene.layouts.is_some();
    let batch = 8 * rayon::current_num_threads();
    for start in (0..trials).step_by(batch) {
        let end = (start + batch).min(trials);
        let results: Vec<Result<Trial>> = (start..end)
            .into_par_iter()
            .map(|i| {
                let s = if random {
                    random_layout(scene, seed * 10_007 + i as u64)?
                } else {
                    scene.clone()
                };
                let outcome = cell.run(&s, seed * 7 + i as u64, params)?;
                let plan = cell.imagine_plan(&s, seed * 7 + i as u64, params)?;
                done();
                Ok(Trial {
                    index: i,
                    scene: s,
                    outcome,
                    plan,
                })
            })
            .collect();
        for t in results {
            each(t?)?;
        }
    }
    Ok(())
}
