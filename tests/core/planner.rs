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

/// The planner for any body: its means are options built by the caller (here two ways of
/// trusting one TX90L arm), imagined with one set of parameters.
#[test]
fn a_planner_of_any_body_judges_each_means_and_refuses_bad_parameters() {
    use std::sync::Arc;

    use bodyschema::kinematics::Chain;
    use bodyschema::pmp::preset;
    use bodyschema::tasks::planner::{PlanParams, ReachOption, ReachPlanner, Trust};

    let model = builtin::load("staubli-tx90l").unwrap();
    let chain = Chain::named(model, "arm").unwrap();
    let twin = Arc::new(preset::chain_twin(&chain, &Knowledge::Exact).unwrap());
    let joints = twin.body.joints.clone();
    let start: Vec<f64> = twin.body.limits.iter().map(|l| l.mid()).collect();
    let point = twin.body.points[0].clone();
    let goal = [600.0, 100.0, 300.0];
    // A box far from the goal: the schema would be extrapolating there.
    let elsewhere = [-2000.0, -1900.0, -2000.0, -1900.0, -2000.0, -1900.0];
    let option = |label: &'static str, b| ReachOption {
        label,
        twin: twin.clone(),
        points: vec![point.clone()],
        grip: None,
        tool: None,
        hands: vec![(point.clone(), b)],
        restarts: twin.body.random_postures(10, 3).into(),
    };
    let planner = ReachPlanner::new(
        joints.clone(),
        start.clone(),
        vec![option("boxed", Some(elsewhere)), option("free", None)],
    )
    .unwrap();
    assert_eq!(planner.means(), ["boxed", "free"]);
    let plan = planner.imagine(&[goal], &PlanParams::default()).unwrap();
    assert_eq!(plan.chosen, Some(1), "{plan:?}");
    assert!(plan.tried[0].verdict == bodyschema::pmp::Verdict::Reached);
    assert!(!plan.tried[0].within_schema && !plan.tried[0].accepted());
    let (_, e) = planner.executed(&plan, goal).unwrap().unwrap();
    assert!(e < 1.0, "{e}");
    // Judged on the goal, the same; and with every means imagined the choice stays the first.
    let goals = PlanParams {
        trust: Trust::Goals,
        ..PlanParams::default()
    };
    assert_eq!(planner.imagine(&[goal], &goals).unwrap().chosen, Some(1));
    let first = ReachPlanner::new(
        joints.clone(),
        start.clone(),
        vec![option("free", None), option("boxed", Some(elsewhere))],
    )
    .unwrap();
    assert_eq!(
        first
            .imagine(&[goal], &PlanParams::default())
            .unwrap()
            .tried
            .len(),
        1
    );
    let all = PlanParams {
        imagine_all: true,
        ..PlanParams::default()
    };
    let plan = first.imagine(&[goal], &all).unwrap();
    assert_eq!((plan.tried.len(), plan.chosen), (2, Some(0)));
    // A start given per plan is the one each means relaxes from.
    let mut q = start.clone();
    q[0] = 0.5 * (twin.body.limits[0].min + start[0]);
    let from = PlanParams {
        start: Some(q),
        restarts: 0,
        ..PlanParams::default()
    };
    let p = first.imagine(&[goal], &from).unwrap();
    assert_eq!(p.tried[0].restarts, 0);
    // Bad input is refused, naming what is wrong.
    let refused = |params: PlanParams, goal: &[[f64; 3]], needle: &str| {
        let e = planner.imagine(goal, &params).unwrap_err().to_string();
        assert!(e.contains(needle), "{needle}: {e}");
    };
    let with = |f: fn(&mut PlanParams)| {
        let mut p = PlanParams::default();
        f(&mut p);
        p
    };
    refused(
        with(|p| p.restarts = 11),
        &[goal],
        "restarts = 11 but means 0 holds 10",
    );
    refused(with(|p| p.restarts = 20_000), &[goal], "restarts = 20000");
    refused(
        with(|p| p.start = Some(vec![0.0; 2])),
        &[goal],
        "start has 2 values",
    );
    refused(
        with(|p| p.start = Some(vec![f64::NAN; 6])),
        &[goal],
        "start[0]",
    );
    refused(with(|p| p.relax.steps = 0), &[goal], "steps");
    refused(PlanParams::default(), &[goal, goal], "2 positions");
    refused(PlanParams::default(), &[[f64::NAN, 0.0, 0.0]], "finite");
    let e = ReachPlanner::new(
        joints[1..].to_vec(),
        start[1..].to_vec(),
        vec![option("x", None)],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains(&format!("'{}'", joints[0])), "{e}");
    let mut nowhere = option("x", None);
    nowhere.points = vec!["nose".into()];
    let e = ReachPlanner::new(joints, start, vec![nowhere])
        .unwrap_err()
        .to_string();
    assert!(e.contains("nose"), "{e}");
}
