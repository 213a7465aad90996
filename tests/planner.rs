//! Choosing the means of a reach by imagination: an arm, the other arm, the torso, a stick.

use bodyschema::kinematics::builtin;
use bodyschema::pmp::preset::{Arms, Knowledge};
use bodyschema::schema::shipped;
use bodyschema::tasks::planner::{Means, ReachPlanner};

#[test]
fn the_planner_picks_the_cheapest_means_that_reaches_and_says_when_none_does() {
    let model = builtin::load("icub").unwrap();
    let schema = shipped::load("icub-right_arm_torso").unwrap();
    let p = ReachPlanner::icub(&model, &Knowledge::Schema(Box::new(schema)), None, 1).unwrap();
    let chosen = |goal: [f64; 3]| {
        let plan = p.plan(goal).unwrap();
        let m = plan.chosen.map(|c| plan.tried[c].means);
        let err = p.executed(&plan, goal).unwrap().map(|(_, e)| e);
        (m, err, plan)
    };
    // In front of the right hand: the right arm alone.
    let (m, e, _) = chosen([-300.0, 100.0, 20.0]);
    assert_eq!(
        m,
        Some(Means::Arm {
            arm: Arms::Right,
            torso: false
        })
    );
    assert!(e.unwrap() < 3.0, "{e:?}");
    // Over on the left, outside the right arm's learnt volume: the left arm (mirrored schema).
    let (m, e, plan) = chosen([-300.0, -120.0, 20.0]);
    assert_eq!(
        m,
        Some(Means::Arm {
            arm: Arms::Left,
            torso: false
        }),
        "{plan:?}"
    );
    assert!(!plan.tried[0].within_schema);
    assert!(e.unwrap() < 3.0, "{e:?}");
    // Far and low: neither arm alone, the right arm once the torso joins.
    let (m, e, plan) = chosen([-420.0, 24.0, -30.0]);
    assert_eq!(
        m,
        Some(Means::Arm {
            arm: Arms::Right,
            torso: true
        }),
        "{plan:?}"
    );
    assert!(plan.tried[0].residual_mm > 10.0);
    assert!(e.unwrap() < 3.0, "{e:?}");
    // High above the learnt volume: no means is trusted there.
    let (m, _, plan) = chosen([-250.0, 0.0, 250.0]);
    assert_eq!(m, None);
    assert_eq!(plan.tried.len(), 4);
    assert!(plan.tried.iter().all(|t| !t.within_schema));
    // Bad input is refused.
    assert!(p.plan([f64::NAN, 0.0, 0.0]).is_err());
    let e = ReachPlanner::icub(&model, &Knowledge::Exact, Some(-5.0), 1)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("stick length"), "{e}");
}

#[test]
fn a_stick_reaches_what_no_arm_does() {
    let model = builtin::load("icub").unwrap();
    let p = ReachPlanner::icub(&model, &Knowledge::Exact, Some(200.0), 1).unwrap();
    assert_eq!(p.means().len(), 5);
    // Far out to the right: beyond both arms with the torso, within the stick's tip.
    let goal = [-300.0, 500.0, 0.0];
    let plan = p.plan(goal).unwrap();
    assert_eq!(plan.chosen, Some(4), "{plan:?}");
    assert!(plan.tried[..4].iter().all(|t| !t.accepted()));
    // The real stick's tip, from the true hands, within the learnt tool map's error.
    let (_, e) = p.executed(&plan, goal).unwrap().unwrap();
    assert!(e < 6.0, "the true tip is {e} mm off");
}
