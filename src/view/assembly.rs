//! The view of one run of the fuse-box assembly (`bodyschema task ... --view`): the robots
//! replaying every step on one timeline, the table, the fuse, the fuse box and its hole, the
//! obstacles, the true hand paths, the grasp and insertion points, and for a two-arm cell the
//! arms' anticipated closest approach and the first plan beside the one that replaced it.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

use super::reach::{TRUE_COLOUR, joint_indices};
use super::{RobotId, Solid, View, locate};
use crate::error::{Error, Result};
use crate::kinematics::Model;
use crate::tasks::assembly::pair::ArmsOutcome;
use crate::tasks::assembly::{AssemblyOutcome, Grasp, StepMotion, Workcell};
use crate::tasks::scene::Scene;

/// The layer of the executed motions (drawn solid).
pub const EXECUTED: &str = "executed";
/// The layer of a two-arm cell's first plan where it was re-planned (drawn translucent).
pub const FIRST_PLAN: &str = "first plan (imagined)";

/// Colour of the paths of the arm that pushes.
const PUSHER_COLOUR: &str = "#5ab4ff";
/// Colour of the fuse's path.
const FUSE_COLOUR: &str = "#ff6b3d";
/// Most points a drawn palm path keeps.
const PATH_POINTS: usize = 60;

fn m3(p: [f64; 3]) -> [f64; 3] {
    [p[0] * 1e-3, p[1] * 1e-3, p[2] * 1e-3]
}

/// A base pose in mm as the view's (m).
fn base_m(base_mm: &Isometry3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(base_mm.translation.vector * 1e-3),
        base_mm.rotation,
    )
}

/// One robot as drawn: its base (world ← base, m), the hand frames drawn, and its start
/// posture (model joint names and positions).
type RobotStart = (Isometry3<f64>, Vec<&'static str>, Vec<String>, Vec<f64>);

/// The cell's model and robots.
struct Drawn<'a> {
    model: &'a Model,
    robots: Vec<RobotStart>,
}

fn drawn(cell: &Workcell) -> Drawn<'_> {
    match cell {
        Workcell::Icub(c) => {
            let mut joints = c.right.body.joints.clone();
            let mut q = c.right_start.clone();
            // The left arm rests where it starts its push; the torso is the right arm's.
            for (j, &v) in c.left.body.joints.iter().zip(&c.left_start) {
                if !joints.contains(j) {
                    joints.push(j.clone());
                    q.push(v);
                }
            }
            Drawn {
                model: c.right_hand.model(),
                robots: vec![(Isometry3::identity(), vec!["r_palm", "l_palm"], joints, q)],
            }
        }
        Workcell::Pair(c) => Drawn {
            model: c.hand.model(),
            robots: [&c.inserter, &c.pusher]
                .iter()
                .map(|r| {
                    (
                        base_m(&r.base),
                        vec!["tcp"],
                        r.twin.body.joints.clone(),
                        r.start.clone(),
                    )
                })
                .collect(),
        },
    }
}

/// The posture the page draws robot `robot` of `view` in at time `t` (s), on `layer`: each
/// motion, in order of start, sets its joints from its start on (the first one also before);
/// the others hold home.
pub fn posture_at(view: &View, robot: RobotId, layer: &str, t: f64) -> Vec<f64> {
    let r = &view.robots[robot.0];
    let mut q: Vec<f64> = r.joints.iter().map(|j| j.home).collect();
    let mut motions: Vec<_> = view
        .motions
        .iter()
        .filter(|m| m.robot == robot.0 && m.layer == layer)
        .collect();
    motions.sort_by(|a, b| a.t[0].total_cmp(&b.t[0]));
    for (k, m) in motions.iter().enumerate() {
        if k > 0 && t < m.t[0] {
            continue;
        }
        let (i, i1, f) = locate(&m.t, t);
        let c = m.joints.len();
        for (k, &j) in m.joints.iter().enumerate() {
            let (a, b) = (m.q[i * c + k], m.q[i1 * c + k]);
            q[j] = a + f * (b - a);
        }
    }
    q
}

fn add_step_motion(
    view: &mut View,
    model: &Model,
    ids: &[RobotId],
    layer: &str,
    m: &StepMotion,
) -> Result<()> {
    let robot = *ids.get(m.robot).ok_or_else(|| {
        Error::Invalid(format!(
            "view: a step moves robot {} of {}",
            m.robot,
            ids.len()
        ))
    })?;
    let joints = joint_indices(model, &m.joints)?;
    let q: Vec<f64> = m.q.iter().flatten().copied().collect();
    view.add_motion(robot, layer, &joints, &m.t_s, &q)
}

/// Every `step`-th of `n` indices and the last.
fn thin(n: usize, most: usize) -> Vec<usize> {
    let every = n.div_ceil(most.max(1)).max(1);
    let mut v: Vec<usize> = (0..n).step_by(every).collect();
    if n > 0 && v.last() != Some(&(n - 1)) {
        v.push(n - 1);
    }
    v
}

/// A step's true hand points `keep` (mm), each at its share of the step's time (s).
fn step_samples(s: &crate::tasks::assembly::Step, keep: Vec<usize>) -> (Vec<f64>, Vec<[f64; 3]>) {
    let n = s.palm_path.len();
    let (t0, t1) = (s.motion.t_s[0], s.motion.end_s());
    let t = keep
        .iter()
        .map(|&i| t0 + (t1 - t0) * i as f64 / (n - 1).max(1) as f64)
        .collect();
    (t, keep.iter().map(|&i| s.palm_path[i]).collect())
}

/// The box's displacement over the pushes (times s, offsets m), as the task moves it: its near
/// face goes where the pushing hand has come furthest along the push, so it follows the hand's
/// advance after contact, and it ends at the outcome's `box_end_mm`.
fn box_track(scene: &Scene, o: &AssemblyOutcome) -> Option<(Vec<f64>, Vec<[f64; 3]>)> {
    let end = o.box_end_mm?;
    let start = scene.fuse_box.position_mm;
    let d = [end[0] - start[0], end[1] - start[1]];
    let total = d[0].hypot(d[1]);
    if total.is_nan() || total < 1e-9 {
        return None;
    }
    let u = [d[0] / total, d[1] / total];
    let (mut t, mut along) = (Vec::new(), Vec::new());
    for s in o.steps.iter().filter(|s| {
        s.name.starts_with("push the box") && !s.palm_path.is_empty() && !s.motion.t_s.is_empty()
    }) {
        let (ts, ps) = step_samples(s, thin(s.palm_path.len(), 2 * PATH_POINTS));
        t.extend(ts);
        along.extend(ps.iter().map(|p| p[0] * u[0] + p[1] * u[1]));
    }
    let furthest = along.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if t.is_empty() || !furthest.is_finite() {
        return None;
    }
    let mut reached = f64::NEG_INFINITY;
    let offsets = along
        .iter()
        .map(|&a| {
            reached = reached.max(a);
            let shift = 1e-3 * (reached - (furthest - total)).max(0.0);
            [u[0] * shift, u[1] * shift, 0.0]
        })
        .collect();
    Some((t, offsets))
}

/// The view of `outcome`, one run of the assembly on `scene` (as written, before any push) in
/// `cell`, titled `title`. Steps last as their motions do on the trial's timeline (1 s per
/// relaxation and per perception loop; the carry 2 s).
pub fn view(
    scene: &Scene,
    cell: &Workcell,
    outcome: &AssemblyOutcome,
    title: &str,
) -> Result<View> {
    let d = drawn(cell);
    let mut v = View::new(title);
    let ids = add_robots(&mut v, &d, outcome)?;
    let moved = outcome.box_end_mm.map(|b| {
        let mut s = scene.clone();
        s.fuse_box.position_mm = b;
        s
    });
    let end_scene = moved.as_ref().unwrap_or(scene);
    add_table(&mut v, scene, end_scene);
    for (i, o) in scene.obstacle.iter().enumerate() {
        v.add_shape(&format!("obstacle {}", i + 1), "#b0b7c3", o);
    }
    add_fuse_box(&mut v, scene, outcome)?;
    add_hand_paths(&mut v, outcome)?;
    add_fuse(&mut v, &d, &ids, scene, outcome)?;
    // Goals: where the hand grasps, and the hole it inserts into (a gripper pointing down).
    let p = cell.params();
    let down = matches!(cell, Workcell::Pair(_)).then_some([0.0, 0.0, -1.0]);
    let fuse = scene.fuse_center();
    v.add_goal(
        "grasp point",
        m3([fuse[0], fuse[1], fuse[2] + p.grasp_height_mm]),
        down,
    );
    v.add_goal("insertion: the hole's centre", m3(end_scene.hole()), down);
    if let Some(a) = &outcome.arms {
        add_approaches(&mut v, a)?;
    }
    notes(&mut v, scene, cell, outcome);
    Ok(v)
}

/// The cell's robots, each at its start posture, and every step's motion (and the first plan
/// where one was replaced).
fn add_robots(v: &mut View, d: &Drawn, outcome: &AssemblyOutcome) -> Result<Vec<RobotId>> {
    let model = d.model;
    let mut ids = Vec::new();
    for (base, points, joints, q) in &d.robots {
        let id = v.add_robot(model, *base, points)?;
        // The start posture, held until each joint's first step.
        let j = joint_indices(model, joints)?;
        v.add_motion(id, EXECUTED, &j, &[0.0], q)?;
        ids.push(id);
    }
    for s in &outcome.steps {
        add_step_motion(v, model, &ids, EXECUTED, &s.motion)?;
    }
    if let Some(arms) = &outcome.arms {
        for m in &arms.first_plan {
            add_step_motion(v, model, &ids, FIRST_PLAN, m)?;
        }
    }
    Ok(ids)
}

/// The table under everything on it, before and after the push, as a slab 20 mm thick.
fn add_table(v: &mut View, scene: &Scene, end_scene: &Scene) {
    let fuse = scene.fuse_center();
    let mut lo = [fuse[0], fuse[1]];
    let mut hi = lo;
    let mut cover = |x: f64, y: f64, r: f64| {
        lo = [lo[0].min(x - r), lo[1].min(y - r)];
        hi = [hi[0].max(x + r), hi[1].max(y + r)];
    };
    for s in [scene, end_scene] {
        let b = &s.fuse_box;
        cover(
            b.position_mm[0],
            b.position_mm[1],
            0.5 * b.size_mm[0].max(b.size_mm[1]),
        );
    }
    for o in &scene.obstacle {
        let c = o.center();
        cover(c[0], c[1], 0.0);
    }
    let margin = 200.0;
    v.add_shape(
        "table",
        "#8a7560",
        &crate::tasks::geometry::Shape::Box {
            center_mm: [
                0.5 * (lo[0] + hi[0]),
                0.5 * (lo[1] + hi[1]),
                scene.table_z_mm - 10.0,
            ],
            size_mm: [
                hi[0] - lo[0] + 2.0 * margin,
                hi[1] - lo[1] + 2.0 * margin,
                20.0,
            ],
        },
    );
}

/// The fuse box, with its hole, sliding where the push took it.
fn add_fuse_box(v: &mut View, scene: &Scene, outcome: &AssemblyOutcome) -> Result<()> {
    let box_colour = "#c9a227";
    let hole_solid = Solid::Cylinder {
        base: m3(scene.hole()),
        radius: 0.5e-3 * scene.fuse_box.hole_diameter_mm,
        height: 1e-3,
    };
    let box_solid = Solid::from_shape(&scene.box_shape());
    match box_track(scene, outcome) {
        Some((t, offsets)) => {
            v.add_solid_track("fuse box (pushed)", box_colour, box_solid, &t, &offsets)?;
            v.add_solid_track("hole", "#1b1b1f", hole_solid, &t, &offsets)?;
        }
        None => {
            v.add_solid("fuse box", box_colour, box_solid)?;
            v.add_solid("hole", "#1b1b1f", hole_solid)?;
        }
    }
    Ok(())
}

/// The true hand paths, each spread over its step's time.
fn add_hand_paths(v: &mut View, outcome: &AssemblyOutcome) -> Result<()> {
    for s in &outcome.steps {
        let n = s.palm_path.len();
        if n == 0 || s.motion.t_s.is_empty() {
            continue;
        }
        let (t, pts) = step_samples(s, thin(n, PATH_POINTS));
        let colour = if s.motion.robot == 1 || s.motion.arm.starts_with("left") {
            PUSHER_COLOUR
        } else {
            TRUE_COLOUR
        };
        let pts: Vec<[f64; 3]> = pts.into_iter().map(m3).collect();
        v.add_path(&format!("{}, true", s.name), colour, false, &t, &pts)?;
    }
    Ok(())
}

/// The fuse: carried from the grasp to the end of the insertion where it was picked, else
/// standing where it was.
fn add_fuse(
    v: &mut View,
    d: &Drawn,
    ids: &[RobotId],
    scene: &Scene,
    outcome: &AssemblyOutcome,
) -> Result<()> {
    let (fuse, f) = (scene.fuse_center(), &scene.fuse);
    let fuse_solid = Solid::Cylinder {
        base: m3([fuse[0], fuse[1], fuse[2] - 0.5 * f.height_mm]),
        radius: 0.5e-3 * f.diameter_mm,
        height: 1e-3 * f.height_mm,
    };
    let Some(g) = &outcome.grasp else {
        return v.add_solid("fuse", "#e03c31", fuse_solid);
    };
    let (times, pts, turns) = carried_fuse(v, d, ids, outcome, g)?;
    let c = m3(fuse);
    let offsets: Vec<[f64; 3]> = pts
        .iter()
        .map(|p| [p[0] - c[0], p[1] - c[1], p[2] - c[2]])
        .collect();
    v.add_solid_motion(
        "fuse (carried)",
        "#e03c31",
        fuse_solid,
        &times,
        &offsets,
        Some(&turns),
    )?;
    v.add_path("fuse, true (carried)", FUSE_COLOUR, false, &times, &pts)
}

/// The held fuse over time: the hand's true pose times the grasp, position and turn, at every
/// sample of the inserter's motion from the grasp to the end of the insertion.
#[allow(clippy::type_complexity)]
fn carried_fuse(
    v: &View,
    d: &Drawn,
    ids: &[RobotId],
    outcome: &AssemblyOutcome,
    g: &Grasp,
) -> Result<(Vec<f64>, Vec<[f64; 3]>, Vec<UnitQuaternion<f64>>)> {
    let model = d.model;
    let frame = model.frame_index(&g.hand)?;
    let base = d.robots[0].0;
    // The hand lets go at the end of the insertion (of the last step where there is none).
    let until = outcome
        .steps
        .iter()
        .rev()
        .find(|s| s.motion.robot == 0 && s.name.starts_with("insert"))
        .map_or(f64::INFINITY, |s| s.motion.end_s());
    let mut times: Vec<f64> = v
        .motions
        .iter()
        .filter(|m| m.robot == ids[0].0 && m.layer == EXECUTED)
        .flat_map(|m| m.t.iter().copied())
        .filter(|&t| t >= g.at_s && t <= until)
        .chain(std::iter::once(g.at_s))
        .collect();
    times.sort_by(f64::total_cmp);
    times.dedup();
    let held = Point3::from(m3(g.fuse_in_hand_mm));
    let mut poses = vec![Isometry3::identity(); model.joints.len()];
    let hands: Vec<Isometry3<f64>> = times
        .iter()
        .map(|&t| {
            model.forward_joints(&posture_at(v, ids[0], EXECUTED, t), &mut poses);
            base * model.frame_pose(frame, &poses)
        })
        .collect();
    let pts: Vec<[f64; 3]> = hands
        .iter()
        .map(|h| {
            let p = h * held;
            [p.x, p.y, p.z]
        })
        .collect();
    // Upright at the grasp (the first time), then turning as the hand turns.
    let grasped = hands[0].rotation.inverse();
    let turns = hands.iter().map(|h| h.rotation * grasped).collect();
    Ok((times, pts, turns))
}

/// The arms' anticipated closest approaches: as scheduled, and pick and push together where
/// that first plan was replaced.
fn add_approaches(v: &mut View, a: &ArmsOutcome) -> Result<()> {
    let mark = |v: &mut View, label: &str, x: &crate::tasks::assembly::Approach| {
        v.add_approach(
            &format!("{label}: {:.0} mm", x.distance_mm),
            m3(x.inserter_mm),
            m3(x.pusher_mm),
            x.distance_mm * 1e-3,
            x.t_s,
        )
    };
    if !a.first_plan.is_empty()
        && let Some(x) = &a.predicted_together
    {
        mark(
            v,
            "anticipated closest approach, pick and push together (first plan)",
            x,
        )?;
    }
    if let Some(x) = &a.predicted {
        mark(v, "anticipated closest approach, as scheduled", x)?;
    }
    Ok(())
}

fn notes(v: &mut View, scene: &Scene, cell: &Workcell, o: &AssemblyOutcome) {
    let cell_name = match cell {
        Workcell::Icub(_) => "the iCub: the right hand inserts, the left pushes",
        Workcell::Pair(_) => "two Staubli TX90L arms: one inserts, the other pushes",
    };
    v.note(format!("scene {}, {cell_name}", scene.name));
    v.note(format!(
        "pick: {} (the hand {:.1} mm from the grasp point)",
        if o.pick { "yes" } else { "no" },
        o.grasp_error_mm
    ));
    if o.pushed {
        v.note(format!("box pushed {:.1} mm", o.push_mm));
    } else {
        v.note("box not pushed");
    }
    v.note(format!(
        "insertion: {} (the fuse's axis {:.1} mm from the hole's centre; {} perception loops)",
        if o.insertion { "yes" } else { "no" },
        o.insertion_error_mm,
        o.align_loops
    ));
    if let Some(a) = &o.arms {
        v.note(format!(
            "arms: {}; closest approach {:.0} mm anticipated, {:.0} mm executed (pick and push \
             together: {:.0} mm anticipated); safety {:.0} mm",
            a.schedule, a.predicted_mm, a.executed_mm, a.predicted_together_mm, a.safety_mm
        ));
        if !a.first_plan.is_empty() {
            v.note(
                "re-planned: the translucent arms replay the first plan (imagined), pick and \
                 push together",
            );
        }
    }
    if let Some(f) = &o.failure {
        v.note(format!("failed: {f}"));
    }
    v.note("time: 1 s per relaxation and per perception loop's move, 2 s for the carry");
}
