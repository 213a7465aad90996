//! The assembly's pipeline in the computed world with a perception model ([`Eye`]): one run of
//! stages that both kinematic cells share, the iCub ([`super::icub`]) and the two-arm
//! industrial cell ([`super::pair`]). A cell is its inserting arm ([`Inserter`]), its second
//! arm ([`SecondArm`], the arm that pushes and whatever it must keep clear of the first) and
//! its [`CellPlan`]:
//!
//! 1. look at the fuse (and, for a cell that plans its push first, at the hole);
//! 2. reach above the seen fuse (imagined first), then the second arm schedules its push;
//! 3. close in on the fuse with the perception loop and judge the grasp on the true hand;
//! 4. the second arm pushes the box while the hole is out of the inserter's imagined reach;
//! 5. lift, carry along a bump path over the seen obstacles and the box;
//! 6. align over the hole with the loop, align again just above it, insert straight down;
//! 7. judge the insertion on the true hand and the true box.

use nalgebra::{Isometry3, Point3};

use super::{
    AssemblyOutcome, AssemblyParams, Failure, Grasp, Stage, Step, StepMotion, carry_params,
    judge_insertion, seen_obstacles, shift_shape, to_mm,
};
use crate::error::Result;
use crate::pmp::{
    Fields, JointField, PmpNetwork, RelaxParams, Relaxation, RestPosture, Trajectory, VirtualPath,
};
use crate::tasks::align::{AlignParams, AlignRig};
use crate::tasks::avoid;
use crate::tasks::geometry::{P3, Shape, dist};
use crate::tasks::perception::Eye;
use crate::tasks::scene::Scene;

/// Each relaxation lasts this long on a trial's timeline (s), and each perception loop's move.
pub(crate) const MOVE_S: f64 = 1.0;

/// A relaxation's result: the final posture, the postures along it, the true hand's path
/// (world, mm).
pub(crate) struct Moved {
    pub q: Vec<f64>,
    pub path: Vec<Vec<f64>>,
    pub true_hand: Vec<P3>,
}

/// A relaxation to make: its goal (world, mm) and steps, the posture imagination found there
/// to pull toward, the path to follow.
#[derive(Clone)]
pub(crate) struct Relax<'p> {
    pub goal: P3,
    pub steps: usize,
    pub toward: Option<Vec<f64>>,
    pub path: Option<&'p VirtualPath>,
}

impl<'p> Relax<'p> {
    /// Straight to `goal` in `steps` steps.
    pub fn to(goal: P3, steps: usize) -> Relax<'p> {
        Relax {
            goal,
            steps,
            toward: None,
            path: None,
        }
    }
    /// Pulled toward the posture `q` (a rest posture of gain 0.01).
    pub fn toward(mut self, q: Vec<f64>) -> Relax<'p> {
        self.toward = Some(q);
        self
    }
    /// Along `path`.
    pub fn along(mut self, path: &'p VirtualPath) -> Relax<'p> {
        self.path = Some(path);
        self
    }
    /// The joint field: the pull toward the imagined posture, if any.
    pub fn joint_field(&self) -> JointField {
        JointField {
            rest: self.toward.clone().map(|posture| RestPosture {
                posture,
                gain: 0.01,
            }),
            ..Default::default()
        }
    }
}

/// Relaxes `body` from `q` in the fields `fields` for `steps` steps, judged on `truth`: the
/// postures along the way and where they truly put `point` (taken to the world by `to_world`).
pub(crate) fn relax_judged(
    body: &PmpNetwork,
    truth: &PmpNetwork,
    fields: &Fields,
    q: &[f64],
    steps: usize,
    point: &str,
    to_world: impl Fn(P3) -> P3,
) -> Result<Moved> {
    let mut r = Relaxation::new(body);
    let mut tr = Trajectory::default();
    let params = RelaxParams {
        steps,
        ..Default::default()
    };
    r.relax(fields, q, &params, Some(&mut tr))?;
    let path: Vec<Vec<f64>> = (0..tr.len()).map(|i| tr.q_at(i).to_vec()).collect();
    let pt = truth.point_index(point)?;
    let mut ws = truth.workspace();
    let mut true_hand = Vec::with_capacity(path.len());
    for q in &path {
        truth.positions(&mut ws, q)?;
        true_hand.push(to_world([ws.x[3 * pt], ws.x[3 * pt + 1], ws.x[3 * pt + 2]]));
    }
    Ok(Moved {
        q: r.posture().to_vec(),
        path,
        true_hand,
    })
}

/// The arm that picks, carries and inserts the fuse, as the stages drive it: imagined through
/// its schema, moved by relaxation, judged on its true hand.
pub(crate) trait Inserter {
    /// Where it starts each trial.
    fn start(&self) -> &[f64];
    /// What the stages call it.
    fn names(&self) -> &InserterNames;
    /// The schema that imagines and relaxes it (world, mm).
    fn body(&self) -> &PmpNetwork;
    /// Imagines reaching `goal` (world, mm) from `q`, with restarts: the posture that gets
    /// there, if one does.
    fn imagine(&self, q: &[f64], goal: P3) -> Result<Option<Vec<f64>>>;
    /// Relaxes the schema from `q` as `r` says.
    fn relax(&self, q: &[f64], r: Relax<'_>) -> Result<Moved>;
    /// The true hand's pose at `q` (world, m).
    fn hand_pose(&self, q: &[f64]) -> Result<Isometry3<f64>>;
    /// The perception loop's rig for a fuse held at `grasp_mm` in the hand's frame.
    fn rig(&self, grasp_mm: P3) -> AlignRig<'_>;

    /// Its joints, in the order of its postures.
    fn joints(&self) -> &[String] {
        &self.body().joints
    }
    /// Where the schema puts the hand at `q` (world, mm).
    fn hand_imagined(&self, q: &[f64]) -> Result<P3> {
        let body = self.body();
        let mut ws = body.workspace();
        body.positions(&mut ws, q)?;
        let i = 3 * body.point_index(self.names().hand_frame)?;
        Ok([ws.x[i], ws.x[i + 1], ws.x[i + 2]])
    }
    /// Imagines a reach and makes it: `None` when imagination says it cannot be done.
    fn reach(&self, q: &[f64], r: Relax<'_>) -> Result<Option<Moved>> {
        match self.imagine(q, r.goal)? {
            Some(qg) => Ok(Some(self.relax(q, r.toward(qg))?)),
            None => Ok(None),
        }
    }
}

/// What the stages call an inserter.
pub(crate) struct InserterNames {
    /// Its name in a replay ("right arm + torso", "inserter").
    pub label: &'static str,
    /// Who reaches, in failure messages ("the right hand", "the inserter").
    pub who: &'static str,
    /// What grasps, in step names and failures ("hand", "TCP").
    pub gripper: &'static str,
    /// The model frame that holds the fuse ("r_palm", "tcp").
    pub hand_frame: &'static str,
}

/// What the stages leave to the cell's second arm: the push, and keeping clear of the inserter.
/// Each hook may stop the trial with a failure.
pub(crate) trait SecondArm {
    /// After the first look at the fuse: a cell that plans its push before the pick looks at
    /// the hole here.
    fn look(&mut self, _t: &mut Trial<'_>) -> Result<Option<Failure>> {
        Ok(None)
    }
    /// With the reach above the fuse imagined: schedules the second arm beside the pick.
    fn schedule(
        &mut self,
        _t: &mut Trial<'_>,
        _above: &Moved,
        _seen_fuse: P3,
    ) -> Result<Option<Failure>> {
        Ok(None)
    }
    /// When the inserter's pick starts on the timeline (s).
    fn pick_delay_s(&self) -> f64 {
        0.0
    }
    /// After the pick, judged or not: a push scheduled beside it runs.
    fn after_pick(&mut self, _t: &mut Trial<'_>) -> Result<Option<Failure>> {
        Ok(None)
    }
    /// Pushes the box while the hole (seen last at `t.seen_hole`) is out of the inserter's
    /// imagined reach from `t.q`.
    fn push_until_reachable(
        &mut self,
        t: &mut Trial<'_>,
        ins: &dyn Inserter,
    ) -> Result<Option<Failure>>;
    /// The carry, imagined, before it runs.
    fn before_carry(&mut self, _t: &mut Trial<'_>, _carry: &Moved) -> Result<Option<Failure>> {
        Ok(None)
    }
    /// The trial ended (done or stopped): what the second arm records in the outcome.
    fn finish(&mut self, _t: &mut Trial<'_>, _done: bool) -> Result<()> {
        Ok(())
    }
}

/// How a cell runs the shared stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct CellPlan {
    /// Imagination checks the hole's reach before the fuse is lifted (from the grasp), else
    /// along the path once lifted.
    pub hole_checked_before_lift: bool,
}

/// One segment of the inserter's timeline: postures equally spaced over its duration, and
/// whether imagination knew it before the carry ran (the reach, the lift, the carry itself; not
/// a perception loop's moves, nor the way down after them).
pub(crate) struct Segment {
    pub postures: Vec<Vec<f64>>,
    pub duration_s: f64,
    pub foreseen: bool,
}

/// A trial as it runs: the outcome so far, the true scene (the box moves when pushed), the eye,
/// the inserter's posture, the timeline's clock and what was seen last of the hole.
pub(crate) struct Trial<'e> {
    pub out: AssemblyOutcome,
    pub scene: Scene,
    pub eye: &'e mut Eye,
    pub noise_mm: f64,
    pub params: AssemblyParams,
    pub q: Vec<f64>,
    pub clock_s: f64,
    pub seen_hole: P3,
    /// The inserter's motions in order, and where the carry's began.
    pub log: Vec<Segment>,
    pub carry_from: usize,
    /// When the carry began on the timeline (s).
    pub carry_s: f64,
}

/// A trial stopped at `stage`.
pub(crate) fn stop(stage: Stage, why: impl Into<String>) -> Option<Failure> {
    Some(Failure::new(stage, why))
}

impl Trial<'_> {
    /// Records a step of the inserter that ran `path` over `duration_s` from `start_s`.
    fn step(&mut self, ins: &dyn Inserter, name: &str, start_s: f64, m: &Moved, duration_s: f64) {
        passed(&mut self.out.inserter_postures, &m.path);
        let mut motion = StepMotion::new(0, ins.names().label, ins.joints(), start_s);
        motion.segment(&m.path, duration_s);
        self.clock_s = motion.end_s();
        self.out.steps.push(Step {
            name: name.into(),
            palm_path: m.true_hand.clone(),
            motion,
        });
        self.log.push(Segment {
            postures: m.path.clone(),
            duration_s,
            foreseen: true,
        });
    }
}

/// Runs the stages on `scene` for the inserter `ins` and the second arm `second`, seen by `eye`
/// of noise `noise_mm` per axis.
pub(crate) fn run(
    ins: &dyn Inserter,
    second: &mut dyn SecondArm,
    plan: CellPlan,
    scene: &Scene,
    eye: &mut Eye,
    noise_mm: f64,
    p: &AssemblyParams,
) -> Result<AssemblyOutcome> {
    scene.validate()?;
    let mut t = Trial {
        out: AssemblyOutcome::empty(),
        scene: scene.clone(),
        eye,
        noise_mm,
        params: p.clone(),
        q: ins.start().to_vec(),
        clock_s: 0.0,
        seen_hole: [0.0; 3],
        log: Vec::new(),
        carry_from: 0,
        carry_s: 0.0,
    };
    let failure = stages(ins, second, plan, &mut t)?;
    second.finish(&mut t, failure.is_none())?;
    if let Some(f) = failure {
        t.out.failure = Some(f);
        return Ok(t.out);
    }
    let pose = ins.hand_pose(&t.q)?;
    let grasp_mm = t.out.grasp.as_ref().map_or([0.0; 3], |g| g.fuse_in_hand_mm);
    judge_insertion(&mut t.out, &t.scene, &pose, grasp_mm);
    Ok(t.out)
}

/// The stages in order; the first failure stops them.
fn stages(
    ins: &dyn Inserter,
    second: &mut dyn SecondArm,
    plan: CellPlan,
    t: &mut Trial<'_>,
) -> Result<Option<Failure>> {
    macro_rules! stop_on {
        ($e:expr) => {
            if let Some(f) = $e {
                return Ok(Some(f));
            }
        };
    }
    let seen_fuse = t.eye.see(t.scene.fuse_center());
    stop_on!(second.look(t)?);
    let above = up(seen_fuse, t.params.grasp_height_mm + 60.0);
    let Some(to_above) = ins.reach(&t.q, Relax::to(above, 60))? else {
        return Ok(stop(
            Stage::Imagination,
            format!("the fuse is out of {}'s reach", ins.names().who),
        ));
    };
    stop_on!(second.schedule(t, &to_above, seen_fuse)?);
    t.step(
        ins,
        "reach above the fuse",
        second.pick_delay_s(),
        &to_above,
        MOVE_S,
    );
    t.q = to_above.q;
    let pose = close_in(ins, t)?;
    let grasped_at = t.clock_s;
    stop_on!(second.after_pick(t)?);
    if !t.out.pick {
        return Ok(stop(
            Stage::Pick,
            format!("the {} missed the fuse", ins.names().gripper),
        ));
    }
    // The fuse now hangs where the hand truly holds it, fixed in the hand's frame.
    let fuse = t.scene.fuse_center();
    let local =
        pose.inverse_transform_point(&Point3::new(fuse[0] * 1e-3, fuse[1] * 1e-3, fuse[2] * 1e-3));
    t.out.grasp = Some(Grasp {
        at_s: grasped_at,
        hand: ins.names().hand_frame.into(),
        fuse_in_hand_mm: [local.x * 1e3, local.y * 1e3, local.z * 1e3],
    });
    t.seen_hole = t.eye.see(t.scene.hole());
    stop_on!(second.push_until_reachable(t, ins)?);
    stop_on!(carry(ins, second, plan, t)?);
    align_and_insert(ins, t)
}

/// Closes in on the fuse with the perception loop on the hand and the fuse seen together, and
/// judges the pick on the true hand. The true hand's pose at the grasp.
fn close_in(ins: &dyn Inserter, t: &mut Trial<'_>) -> Result<Isometry3<f64>> {
    let p = &t.params;
    let fuse = t.scene.fuse_center();
    let a = ins.rig([0.0; 3]).align(
        &t.q,
        fuse,
        t.eye,
        t.noise_mm,
        &AlignParams {
            tolerance_mm: p.grasp_tolerance_mm,
            approach_mm: [0.0, 0.0, p.grasp_height_mm],
            ..Default::default()
        },
    )?;
    loop_segments(&mut t.log, &a.postures);
    t.out.inserter_postures.extend(a.postures.iter().cloned());
    t.q = a.q.clone();
    t.out.hand_sightings = a.sightings();
    let mut motion = StepMotion::new(0, ins.names().label, ins.joints(), t.clock_s);
    motion.segment(&a.postures, loops_s(&a.postures));
    t.clock_s = motion.end_s();
    t.out.steps.push(Step {
        name: format!("close in on the fuse ({}–fuse loop)", ins.names().gripper),
        palm_path: a.loops.iter().map(|l| l.true_fuse).collect(),
        motion,
    });
    let pose = ins.hand_pose(&t.q)?;
    let hand = to_mm(pose * Point3::origin());
    t.out.grasp_error_mm = dist(hand, up(fuse, t.params.grasp_height_mm));
    t.out.pick = t.out.grasp_error_mm <= t.params.grasp_tolerance_mm;
    Ok(pose)
}

/// Lifts the fuse, then carries it along a bump path over the obstacles and the box (as seen)
/// for the fuse hanging under the hand, to above the seen hole.
fn carry(
    ins: &dyn Inserter,
    second: &mut dyn SecondArm,
    plan: CellPlan,
    t: &mut Trial<'_>,
) -> Result<Option<Failure>> {
    let p = t.params.clone();
    let raised = seen_obstacles(&t.scene, t.eye, t.seen_hole, p.grasp_height_mm);
    let goal = up(t.seen_hole, p.approach_mm + p.grasp_height_mm);
    let lift = up(ins.hand_imagined(&t.q)?, 40.0);
    let hole_unreached = || format!("the hole is out of {}'s reach", ins.names().who);
    let toward = if plan.hole_checked_before_lift {
        let Some(qg) = ins.imagine(&t.q, goal)? else {
            return Ok(stop(Stage::Imagination, hole_unreached()));
        };
        Some(qg)
    } else {
        None
    };
    let m = ins.relax(&t.q, Relax::to(lift, 20))?;
    t.q = m.q.clone();
    (t.carry_from, t.carry_s) = (t.log.len(), t.clock_s);
    t.step(ins, "lift the fuse", t.clock_s, &m, MOVE_S);
    let Some(path) = avoid::plan(lift, goal, &raised, &carry_params(&t.scene))? else {
        return Ok(stop(Stage::Path, "no path over the obstacles to the hole"));
    };
    let m = match toward {
        Some(qg) => ins.relax(&t.q, Relax::to(goal, 100).toward(qg).along(&path.path))?,
        None => match ins.reach(&t.q, Relax::to(goal, 100).along(&path.path))? {
            Some(m) => m,
            None => return Ok(stop(Stage::Imagination, hole_unreached())),
        },
    };
    if let Some(f) = second.before_carry(t, &m)? {
        return Ok(Some(f));
    }
    t.q = m.q.clone();
    t.step(
        ins,
        "carry the fuse over the hole",
        t.clock_s,
        &m,
        2.0 * MOVE_S,
    );
    Ok(None)
}

/// Aligns the fuse over the hole with the perception loop, again just above it (the fuse's
/// bottom 2 mm over it) to the insertion's tolerance, then inserts straight down.
fn align_and_insert(ins: &dyn Inserter, t: &mut Trial<'_>) -> Result<Option<Failure>> {
    let p = t.params.clone();
    let grasp_mm = t.out.grasp.as_ref().map_or([0.0; 3], |g| g.fuse_in_hand_mm);
    let low = 0.5 * t.scene.fuse.height_mm + 2.0;
    // The insert step replays the second alignment, then the way down.
    let mut insert = StepMotion::new(0, ins.names().label, ins.joints(), t.clock_s);
    for (approach, tol) in [(p.approach_mm, 5.0), (low, p.insert_tolerance_mm)] {
        let a = ins.rig(grasp_mm).align(
            &t.q,
            t.scene.hole(),
            t.eye,
            t.noise_mm,
            &AlignParams {
                approach_mm: [0.0, 0.0, approach],
                tolerance_mm: tol,
                ..Default::default()
            },
        )?;
        t.out.align_loops += a.loops.len();
        loop_segments(&mut t.log, &a.postures);
        t.out.inserter_postures.extend(a.postures.iter().cloned());
        t.q = a.q.clone();
        if approach == p.approach_mm {
            let mut motion = StepMotion::new(0, ins.names().label, ins.joints(), t.clock_s);
            motion.segment(&a.postures, loops_s(&a.postures));
            t.clock_s = motion.end_s();
            insert = StepMotion::new(0, ins.names().label, ins.joints(), t.clock_s);
            t.out.steps.push(Step {
                name: "align (perception loop)".into(),
                palm_path: a.loops.iter().map(|l| l.true_fuse).collect(),
                motion,
            });
        } else {
            insert.segment(&a.postures, loops_s(&a.postures));
        }
    }
    let hand = ins.hand_imagined(&t.q)?;
    let m = ins.relax(&t.q, Relax::to([hand[0], hand[1], hand[2] - low], 20))?;
    t.q = m.q.clone();
    passed(&mut t.out.inserter_postures, &m.path);
    insert.segment(&m.path, MOVE_S);
    t.log.push(Segment {
        postures: m.path.clone(),
        duration_s: MOVE_S,
        foreseen: false,
    });
    t.out.steps.push(Step {
        name: "insert".into(),
        palm_path: m.true_hand,
        motion: insert,
    });
    Ok(None)
}

/// The carry's bump path, imagined: from `lift` to above `hole` (the hole as seen, where a push
/// leaves it) over the obstacles and the box there, all raised by the fuse's hang. The bump's
/// height (mm; 0 straight), `None` when no path clears them.
pub(crate) fn imagined_bump(
    scene: &Scene,
    hole: P3,
    lift: P3,
    p: &AssemblyParams,
) -> Result<Option<f64>> {
    let (h, hang) = (scene.hole(), p.grasp_height_mm);
    let mut obstacles: Vec<Shape> = scene
        .obstacle
        .iter()
        .map(|o| shift_shape(o, [0.0, 0.0, hang]))
        .collect();
    obstacles.push(shift_shape(
        &scene.box_shape(),
        [hole[0] - h[0], hole[1] - h[1], hole[2] - h[2] + hang],
    ));
    let goal = up(hole, p.approach_mm + hang);
    let plan = avoid::plan(lift, goal, &obstacles, &carry_params(scene))?;
    Ok(plan.map(|pl| pl.path.legs[0].bump_mm))
}

/// The eye of a trial of `scene` seeded by `seed` (the scene checked first).
pub(crate) fn seeded_eye(scene: &Scene, seed: u64) -> Result<Eye> {
    scene.validate()?;
    Eye::new(&scene.perception, scene.view_center(), seed)
}

/// `x` raised by `h` mm.
pub(crate) fn up(x: P3, h: f64) -> P3 {
    [x[0], x[1], x[2] + h]
}

/// How long a perception loop's moves take on the timeline: [`MOVE_S`] each.
pub(crate) fn loops_s(postures: &[Vec<f64>]) -> f64 {
    MOVE_S * postures.len().saturating_sub(1) as f64
}

/// A perception loop's moves on the timeline: one segment per move, found as it ran.
fn loop_segments(log: &mut Vec<Segment>, postures: &[Vec<f64>]) {
    for w in postures.windows(2) {
        log.push(Segment {
            postures: w.to_vec(),
            duration_s: MOVE_S,
            foreseen: false,
        });
    }
}

/// Where the camera can look at an arm along a motion it ran: ten postures and its end.
pub(crate) fn passed(postures: &mut Vec<Vec<f64>>, path: &[Vec<f64>]) {
    let every = (path.len() / 10).max(1);
    postures.extend(path.iter().step_by(every).cloned());
    postures.extend(path.last().cloned());
}
