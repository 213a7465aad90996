//! The pusher's push: where it meets the box, the smallest push imagination accepts, the push
//! imagined and made, and what it truly did to the box.

use super::{PUSHER, PairCell};
use crate::error::Result;
use crate::tasks::assembly::kinematic::{MOVE_S, Moved, Relax, Trial, passed};
use crate::tasks::assembly::{AssemblyParams, Step, StepMotion};
use crate::tasks::geometry::P3;
use crate::tasks::perception::Eye;
use crate::tasks::scene::Scene;
use crate::tasks::two_robots::Robot;

/// Where the push happens: the contact point behind the box (world, mm), the unit push
/// direction (horizontal, from the pusher's base toward the inserter's).
pub(super) fn push_geometry(
    scene: &Scene,
    cell: &PairCell,
    seen_hole: P3,
    r: f64,
) -> (P3, P3, f64) {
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
pub(super) fn push_waypoints(contact: P3, d: P3, s: f64) -> [P3; 4] {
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

/// The smallest push (a multiple of 20 mm up to the largest allowed; 0: none needed) that
/// brings the hole seen at `seen_hole` within the inserter's upright reach from `q`, imagined.
pub(super) fn smallest_push(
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

/// Imagines the pusher's push of `s` mm from `q` (every waypoint, then back to rest): the
/// moves, or the first waypoint out of reach.
pub(super) fn plan_push(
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
        let Some(m) = cell.reach(pus, &q, Relax::to(g, 40))? else {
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
    cell.relax(pus, q, Relax::to(home, 40).toward(pus.start.clone()))
}

/// Pushes the box (truly as in `scene`, seen through `seen_hole`) by `s` mm: the pusher goes
/// above and behind the seen contact, then looks at its finger and the box together (their
/// shared bias cancels in the gap between them) and pushes from where its finger truly is; backs
/// off and returns to rest. `None` when a goal is out of the pusher's reach.
pub(super) fn execute_push(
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
        let Some(m) = cell.reach(pus, &q, Relax::to(*g, 40))? else {
            return Ok(None);
        };
        q = m.q.clone();
        moves.push(m);
    }
    let mut ws = pus.twin.body.workspace();
    pus.twin.body.positions(&mut ws, &q)?;
    let t = pus.twin.body.point_index("tcp")?;
    let finger = PairCell::to_world(pus, [ws.x[3 * t], ws.x[3 * t + 1], ws.x[3 * t + 2]]);
    let truly = *moves[1].true_hand.last().unwrap_or(&finger);
    let (seen_finger, seen_box) = (eye.see(truly), eye.see(scene.hole()));
    let gap = (seen_box[0] - seen_finger[0]) * d[0] + (seen_box[1] - seen_finger[1]) * d[1]
        - half
        - p.hand_radius_mm;
    let along = |x: f64, up: f64| [finger[0] + d[0] * x, finger[1] + d[1] * x, finger[2] + up];
    for g in [along(gap + s, 0.0), along(gap + s - 40.0, 80.0)] {
        let Some(m) = cell.reach(pus, &q, Relax::to(g, 40))? else {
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

/// Moves the true box by what the pusher's true TCP paths did to it; records the push.
pub(super) fn push_box(
    t: &mut Trial<'_>,
    cell: &PairCell,
    seen_hole: P3,
    moves: &[Moved],
    start_s: f64,
) -> f64 {
    let (scene, out, p) = (&mut t.scene, &mut t.out, &t.params);
    let (_, d, half) = push_geometry(scene, cell, seen_hole, p.hand_radius_mm);
    let b = &scene.fuse_box;
    let across = 0.5 * (b.size_mm[0] * d[1].abs() + b.size_mm[1] * d[0].abs());
    let top = scene.table_z_mm + b.size_mm[2];
    let mut moved_total = 0.0;
    for m in moves {
        passed(&mut out.pusher_postures, &m.path);
        let c = scene.fuse_box.position_mm;
        let moved = pushed_by(&m.true_hand, c, d, half, across, top, p.hand_radius_mm);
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
            palm_path: m.true_hand.clone(),
            motion,
        });
    }
    clock
}
