//! The two arms beside each other: the pick and the push scheduled from their imagined motions,
//! their clearance imagined and executed, and the pusher's part of a trial.

use super::push::{execute_push, plan_push, push_box, push_geometry, smallest_push};
use super::{CLEAR_LIFT_MM, DT_S, INSERTER, PUSHER, PairCell, TcpArm};
use crate::error::{Error, Result};
use crate::tasks::assembly::kinematic::{
    Inserter, MOVE_S, Moved, Relax, SecondArm, Segment, Trial, passed, stop, up,
};
use crate::tasks::assembly::{Approach, Failure, Stage, Step, StepMotion};
use crate::tasks::geometry::P3;
use crate::tasks::two_robots::{self, Motion};

/// An arm's postures over time: segments of equally spaced postures, each lasting its duration.
#[derive(Default, Clone)]
pub(super) struct Timeline {
    pub(super) segments: Vec<(Vec<Vec<f64>>, f64)>,
}

impl Timeline {
    /// The segments of the inserter's log, in order.
    pub(super) fn of<'s>(log: impl IntoIterator<Item = &'s Segment>) -> Timeline {
        let mut t = Timeline::default();
        for s in log {
            t.push(s.postures.clone(), s.duration_s);
        }
        t
    }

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
        two_robots::closest_approach(&cell.inserter, a, &cell.pusher, b, imagined, DT_S)?;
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

/// The pusher through one trial: its posture, the push it makes, and what the schedule
/// predicted and the executed motions did to the arms' clearance.
pub(in crate::tasks::assembly) struct Pusher<'c> {
    cell: &'c PairCell,
    qp: Vec<f64>,
    push_mm: f64,
    pick_delay_s: f64,
    push_delay_s: f64,
    /// The pusher's imagined push, to schedule it beside the pick.
    push_line: Timeline,
    predicted_mm: f64,
    predicted_at: Option<Approach>,
    together_at: Option<Approach>,
    executed_mm: f64,
    schedule: Option<(Schedule, Vec<StepMotion>)>,
    /// The arms' outcome as it stood after the pick: what a trial stopped later reports.
    arms: Option<ArmsOutcome>,
    pushes: usize,
    lifted: bool,
}

impl<'c> Pusher<'c> {
    pub(super) fn new(cell: &'c PairCell) -> Pusher<'c> {
        Pusher {
            cell,
            qp: cell.pusher.start.clone(),
            push_mm: 0.0,
            pick_delay_s: 0.0,
            push_delay_s: 0.0,
            push_line: Timeline::default(),
            predicted_mm: f64::INFINITY,
            predicted_at: None,
            together_at: None,
            executed_mm: f64::INFINITY,
            schedule: None,
            arms: None,
            pushes: 0,
            lifted: false,
        }
    }

    /// Keeps `a` as the predicted closest approach where it is closer.
    fn predicted(&mut self, a: Approach) {
        self.predicted_mm = self.predicted_mm.min(a.distance_mm);
        match &mut self.predicted_at {
            Some(best) => closer(best, a),
            None => self.predicted_at = Some(a),
        }
    }

    /// Chooses how pick and push run: together when their imagined links keep the safety
    /// margin, else one after the other; `None` when no order does.
    fn choose(
        &self,
        pick: &Timeline,
        m_pick: &Motion,
        m_push: &Motion,
        together: f64,
    ) -> Result<Option<(Schedule, f64, f64)>> {
        let (cell, ins, pus) = (self.cell, &self.cell.inserter, &self.cell.pusher);
        if self.push_mm == 0.0 {
            return Ok(Some((Schedule::InserterAlone, 0.0, 0.0)));
        }
        if together >= cell.safety_mm {
            return Ok(Some((Schedule::Together, 0.0, 0.0)));
        }
        let later = self.push_line.motion(m_pick.end_s(), &pus.start);
        if clearance(cell, m_pick, &later, true)? >= cell.safety_mm {
            return Ok(Some((Schedule::InserterFirst, 0.0, m_pick.end_s())));
        }
        let later = pick.motion(m_push.end_s(), &ins.start);
        if clearance(cell, &later, m_push, true)? >= cell.safety_mm {
            return Ok(Some((Schedule::PusherFirst, m_push.end_s(), 0.0)));
        }
        Ok(None)
    }

    /// The inserter holds at `q` while the pusher pushes again by `self.push_mm`; it first
    /// lifts the fuse out of the pusher's way (once) where the arms would come too close.
    fn push_again(&mut self, t: &mut Trial<'_>) -> Result<Option<Failure>> {
        let (cell, pus) = (self.cell, &self.cell.pusher);
        let p = &t.params;
        let (contact, d, _) = push_geometry(&t.scene, cell, t.seen_hole, p.hand_radius_mm);
        let Ok(planned) = plan_push(cell, &self.qp, contact, d, self.push_mm)? else {
            return Ok(stop(
                Stage::Imagination,
                "push again: out of the pusher's reach",
            ));
        };
        let mut line = Timeline::default();
        for m in planned {
            line.push(m.path, MOVE_S);
        }
        let planned_push = line.motion(0.0, &pus.start);
        let mut clear_at = approach_at(cell, &held(&t.q), &planned_push, true, t.clock_s)?;
        if clear_at.distance_mm < cell.safety_mm && !self.lifted {
            if let Some(f) = self.lift_clear(t)? {
                return Ok(Some(f));
            }
            clear_at = approach_at(cell, &held(&t.q), &planned_push, true, t.clock_s)?;
        }
        if clear_at.distance_mm < cell.safety_mm {
            return Ok(stop(
                Stage::Imagination,
                "push again: the arms would come within the safety margin",
            ));
        }
        let Some((done, end)) = self.make_push(t, t.clock_s)? else {
            return Ok(stop(
                Stage::Imagination,
                "push again: the contact seen is out of the pusher's reach",
            ));
        };
        let e = done.motion(0.0, &pus.start);
        self.predicted(clear_at);
        self.executed_mm = self
            .executed_mm
            .min(clearance(cell, &held(&t.q), &e, false)?);
        t.clock_s = end;
        Ok(None)
    }

    /// Makes the push of `self.push_mm` seen now from `self.qp`, moving the true box: the
    /// pusher's motion and when its steps (from `start_s`) end on the timeline. `None`: a goal
    /// is out of the pusher's reach.
    fn make_push(&mut self, t: &mut Trial<'_>, start_s: f64) -> Result<Option<(Timeline, f64)>> {
        let p = &t.params;
        let seen_hole = t.seen_hole;
        let moves = execute_push(
            self.cell,
            &t.scene,
            t.eye,
            &self.qp,
            seen_hole,
            self.push_mm,
            p,
        )?;
        let Some(moves) = moves else {
            return Ok(None);
        };
        let mut done = Timeline::default();
        for m in &moves {
            done.push(m.path.clone(), MOVE_S);
        }
        self.qp = moves.last().map_or(self.qp.clone(), |m| m.q.clone());
        let end = push_box(t, self.cell, seen_hole, &moves, start_s);
        Ok(Some((done, end)))
    }

    /// Re-routes: the inserter lifts the fuse out of the pusher's way.
    fn lift_clear(&mut self, t: &mut Trial<'_>) -> Result<Option<Failure>> {
        let cell = self.cell;
        let ins = TcpArm(cell);
        let goal = up(ins.hand_imagined(&t.q)?, CLEAR_LIFT_MM);
        let Some(m) = ins.reach(&t.q, Relax::to(goal, 30))? else {
            return Ok(stop(
                Stage::Imagination,
                "push again: the inserter cannot lift clear",
            ));
        };
        let mi = Timeline {
            segments: vec![(m.path.clone(), MOVE_S)],
        }
        .motion(0.0, &cell.inserter.start);
        let still = held(&self.qp);
        self.predicted(approach_at(cell, &mi, &still, true, t.clock_s)?);
        self.executed_mm = self.executed_mm.min(clearance(cell, &mi, &still, false)?);
        passed(&mut t.out.inserter_postures, &m.path);
        t.q = m.q.clone();
        let mut motion = StepMotion::new(0, INSERTER, &cell.inserter.twin.body.joints, t.clock_s);
        motion.segment(&m.path, MOVE_S);
        t.clock_s = motion.end_s();
        t.out.steps.push(Step {
            name: "lift the fuse out of the pusher's way".into(),
            palm_path: m.true_hand,
            motion,
        });
        self.lifted = true;
        Ok(None)
    }
}

impl SecondArm for Pusher<'_> {
    fn look(&mut self, t: &mut Trial<'_>) -> Result<Option<Failure>> {
        t.seen_hole = t.eye.see(t.scene.hole());
        match smallest_push(self.cell, &t.scene, t.seen_hole, &t.q, &t.params)? {
            Some(s) => {
                self.push_mm = s;
                Ok(None)
            }
            None => Ok(stop(
                Stage::Imagination,
                "no push brings the box into the inserter's reach",
            )),
        }
    }

    fn schedule(
        &mut self,
        t: &mut Trial<'_>,
        above: &Moved,
        seen_fuse: P3,
    ) -> Result<Option<Failure>> {
        let (cell, ins, pus) = (self.cell, &self.cell.inserter, &self.cell.pusher);
        let p = &t.params;
        let mut pick = Timeline::default();
        pick.push(above.path.clone(), MOVE_S);
        let close_in = cell.relax(
            ins,
            &above.q,
            Relax::to(up(seen_fuse, p.grasp_height_mm), 30),
        )?;
        pick.push(close_in.path, MOVE_S);
        if self.push_mm > 0.0 {
            let (contact, d, _) = push_geometry(&t.scene, cell, t.seen_hole, p.hand_radius_mm);
            match plan_push(cell, &self.qp, contact, d, self.push_mm)? {
                Ok(moves) => {
                    for m in moves {
                        self.push_line.push(m.path, MOVE_S);
                    }
                }
                Err(k) => {
                    return Ok(stop(
                        Stage::Imagination,
                        format!("push: waypoint {k} out of the pusher's reach"),
                    ));
                }
            }
        }
        let m_pick = pick.motion(0.0, &ins.start);
        let m_push = self.push_line.motion(0.0, &pus.start);
        let together_at = approach_at(cell, &m_pick, &m_push, true, 0.0)?;
        let Some((schedule, pick_delay, push_delay)) =
            self.choose(&pick, &m_pick, &m_push, together_at.distance_mm)?
        else {
            return Ok(stop(
                Stage::Imagination,
                "no schedule of pick and push keeps the arms apart",
            ));
        };
        (self.pick_delay_s, self.push_delay_s) = (pick_delay, push_delay);
        self.predicted(approach_at(
            cell,
            &pick.motion(pick_delay, &ins.start),
            &self.push_line.motion(push_delay, &pus.start),
            true,
            0.0,
        )?);
        self.together_at = Some(together_at);
        // The plan imagined first, kept to show beside the schedule that replaced it.
        let first_plan = if matches!(schedule, Schedule::InserterFirst | Schedule::PusherFirst) {
            vec![
                pick.replay(0, INSERTER, &ins.twin.body.joints, 0.0),
                self.push_line.replay(1, PUSHER, &pus.twin.body.joints, 0.0),
            ]
        } else {
            Vec::new()
        };
        self.schedule = Some((schedule, first_plan));
        Ok(None)
    }

    fn pick_delay_s(&self) -> f64 {
        self.pick_delay_s
    }

    fn after_pick(&mut self, t: &mut Trial<'_>) -> Result<Option<Failure>> {
        let (cell, ins, pus) = (self.cell, &self.cell.inserter, &self.cell.pusher);
        let mut push_done = Timeline::default();
        if self.push_mm > 0.0 {
            let Some((done, end)) = self.make_push(t, self.push_delay_s)? else {
                return Ok(stop(
                    Stage::Imagination,
                    "push: the contact seen is out of the pusher's reach",
                ));
            };
            push_done = done;
            t.clock_s = t.clock_s.max(end);
            t.out.pushed = true;
        }
        let ins_line = Timeline::of(&t.log);
        self.executed_mm = clearance(
            cell,
            &ins_line.motion(self.pick_delay_s, &ins.start),
            &push_done.motion(self.push_delay_s, &pus.start),
            false,
        )?;
        let executed_together = clearance(
            cell,
            &ins_line.motion(0.0, &ins.start),
            &push_done.motion(0.0, &pus.start),
            false,
        )?;
        let (schedule, first_plan) = self
            .schedule
            .take()
            .ok_or_else(|| Error::Invalid("the pick ran before the arms were scheduled".into()))?;
        let together = self.together_at.map_or(f64::INFINITY, |a| a.distance_mm);
        self.arms = Some(ArmsOutcome {
            schedule,
            predicted_mm: self.predicted_mm,
            predicted_together_mm: together,
            executed_mm: self.executed_mm,
            executed_together_mm: executed_together,
            safety_mm: cell.safety_mm,
            predicted: self.predicted_at,
            predicted_together: self.together_at.filter(|_| self.push_mm > 0.0),
            first_plan,
        });
        self.pushes = usize::from(self.push_mm > 0.0);
        Ok(None)
    }

    fn push_until_reachable(
        &mut self,
        t: &mut Trial<'_>,
        _ins: &dyn Inserter,
    ) -> Result<Option<Failure>> {
        loop {
            match smallest_push(self.cell, &t.scene, t.seen_hole, &t.q, &t.params)? {
                Some(0.0) => return Ok(None),
                Some(s) if self.pushes < t.params.max_pushes => self.push_mm = s,
                _ => {
                    return Ok(stop(
                        Stage::Imagination,
                        "the box is still out of reach after the pushes",
                    ));
                }
            }
            self.pushes += 1;
            if let Some(f) = self.push_again(t)? {
                return Ok(Some(f));
            }
            t.seen_hole = t.eye.see(t.scene.hole());
        }
    }

    fn before_carry(&mut self, _t: &mut Trial<'_>, carry: &Moved) -> Result<Option<Failure>> {
        let cell = self.cell;
        let carry = Timeline {
            segments: vec![(carry.path.clone(), 2.0 * MOVE_S)],
        }
        .motion(0.0, &cell.inserter.start);
        if clearance(cell, &carry, &held(&self.qp), true)? < cell.safety_mm {
            return Ok(stop(
                Stage::Imagination,
                "the carry would come within the safety margin of the pusher",
            ));
        }
        Ok(None)
    }

    fn finish(&mut self, t: &mut Trial<'_>, done: bool) -> Result<()> {
        let Some(mut arms) = self.arms.clone() else {
            return Ok(());
        };
        if done {
            // The pusher waits at rest through the carry and the insertion.
            let cell = self.cell;
            let still = held(&self.qp);
            let rest = &cell.inserter.start;
            let carried = &t.log[t.carry_from..];
            let imagined = Timeline::of(carried.iter().filter(|s| s.foreseen)).motion(0.0, rest);
            self.predicted(approach_at(cell, &imagined, &still, true, t.carry_s)?);
            let executed = Timeline::of(carried).motion(0.0, rest);
            self.executed_mm = self
                .executed_mm
                .min(clearance(cell, &executed, &still, false)?);
            arms.predicted_mm = self.predicted_mm;
            arms.predicted = self.predicted_at;
            arms.executed_mm = self.executed_mm;
        }
        t.out.arms = Some(arms);
        Ok(())
    }
}

/// An arm holding posture `q`.
fn held(q: &[f64]) -> Motion {
    Motion {
        delay_s: 0.0,
        tau_s: DT_S,
        q: vec![q.to_vec()],
    }
}
