//! Two robots: capsule clearances over time, collision prediction and re-planning by waiting.

use bodyschema::kinematics::{Chain, builtin};
use bodyschema::pmp::preset::{self, Knowledge};
use bodyschema::tasks::two_robots::*;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

fn cell() -> (Robot, Robot) {
    let model = builtin::load("staubli-tx90l").unwrap();
    let chain = Chain::named(model, "arm")
        .unwrap()
        .with_points(&["elbow", "wrist", "tcp"])
        .unwrap();
    let twin = preset::chain_twin(&chain, &Knowledge::Exact).unwrap();
    // The candle: the arm vertical (Staubli's zero posture).
    let start = vec![0.0; 6];
    let mk = |base| Robot {
        twin: twin.clone(),
        base,
        shoulder_mm: [0.0, 0.0, 478.0],
        radii_mm: TX90_RADII_MM,
        start: start.clone(),
    };
    (
        mk(Isometry3::identity()),
        mk(Isometry3::from_parts(
            Translation3::new(1300.0, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
        )),
    )
}

#[test]
fn motions_hold_their_ends_and_interpolate_between_samples() {
    let m = Motion {
        delay_s: 0.5,
        tau_s: 1.0,
        q: vec![vec![0.0, 0.0], vec![1.0, 2.0], vec![2.0, 4.0]],
    };
    let mut q = [0.0; 2];
    m.at(0.0, &mut q);
    assert_eq!(q, [0.0, 0.0]);
    m.at(0.75, &mut q);
    assert_eq!(q, [0.5, 1.0]);
    m.at(9.0, &mut q);
    assert_eq!(q, [2.0, 4.0]);
    assert_eq!(m.end_s(), 1.5);
}

#[test]
fn the_cell_is_symmetric_and_the_starts_are_apart() {
    let (a, b) = cell();
    let still = |r: &Robot| Motion {
        delay_s: 0.0,
        tau_s: 1.0,
        q: vec![r.start.clone()],
    };
    let (d, ..) = closest_approach(&a, &still(&a), &b, &still(&b), false, 0.1).unwrap();
    assert!(d > 100.0, "the start postures are {d} mm apart");
    let (d2, ..) = closest_approach(&b, &still(&b), &a, &still(&a), false, 0.1).unwrap();
    assert!((d - d2).abs() < 1e-9);
}

#[test]
fn a_collision_is_predicted_and_waiting_removes_it() {
    let (a, b) = cell();
    // Both TCPs to the middle of the cell at once: they meet.
    let o = plan_pair(
        &a,
        [650.0, 0.0, 600.0],
        &b,
        [650.0, 0.0, 600.0],
        1.0,
        40,
        20.0,
        0.01,
    )
    .unwrap();
    assert!(o.executed_collision && o.predicted_collision, "{o:?}");
    assert_ne!(o.plan, PairPlan::Together);
    assert!(o.replanned_executed_mm >= 0.0, "{o:?}");
    // Goals on either side: no collision, both move together.
    let o = plan_pair(
        &a,
        [500.0, -250.0, 500.0],
        &b,
        [800.0, 250.0, 500.0],
        1.0,
        40,
        20.0,
        0.01,
    )
    .unwrap();
    assert!(!o.predicted_collision && !o.executed_collision, "{o:?}");
    assert_eq!(o.plan, PairPlan::Together);
    assert!(o.predicted_mm >= 20.0);
}
