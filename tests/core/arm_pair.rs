//! The two-arm Staubli cell: its scene, the assembly with a push, the arms' schedule and
//! clearance.

use bodyschema::kinematics::builtin;
use bodyschema::schema::shipped;
use bodyschema::tasks::assembly::pair::{self as arm_pair, PairCell};
use bodyschema::tasks::assembly::{self, Workcell};
use bodyschema::tasks::scene::Scene;

fn cell(scene: &Scene) -> PairCell {
    let model = builtin::load("staubli-tx90l").unwrap();
    let links = shipped::load("staubli-tx90l-links").unwrap();
    PairCell::staubli(&model, &links, scene).unwrap()
}

fn err(text: &str) -> String {
    Scene::parse(text).unwrap_err().to_string()
}

#[test]
fn two_arm_scenes_are_checked() {
    let good = Scene::staubli_cell().to_toml();
    assert_eq!(Scene::parse(&good).unwrap(), Scene::staubli_cell());
    // The commented example is the built-in cell with an obstacle.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/scenes/staubli-fuse-box.toml");
    let mut example = Scene::load(&path).unwrap();
    assert_eq!(example.obstacle.len(), 1);
    example.obstacle.clear();
    example.name = "staubli-fuse-box".into();
    assert_eq!(example, Scene::staubli_cell());
    let text = std::fs::read_to_string(&path).unwrap();
    let bad = text.replace("yaw_deg = 180.0", "yaw = 180.0");
    assert!(err(&bad).contains("yaw"), "{}", err(&bad));
    // No pusher for a two-arm robot, a pusher for the iCub, bases too close, a robot we have
    // no cell for.
    let with = |f: &dyn Fn(&mut Scene)| {
        let mut s = Scene::staubli_cell();
        f(&mut s);
        err(&s.to_toml())
    };
    let e = with(&|s| s.pusher = None);
    assert!(e.contains("needs [pusher]"), "{e}");
    let e = with(&|s| s.pusher.as_mut().unwrap().base_mm = [300.0, 0.0, 0.0]);
    assert!(e.contains("pusher.base_mm"), "{e}");
    let e = with(&|s| s.pusher.as_mut().unwrap().yaw_deg = f64::INFINITY);
    assert!(e.contains("pusher"), "{e}");
    let e = with(&|s| s.robot = "staubli-rx130b".into());
    assert!(e.contains("staubli-rx130b"), "{e}");
    let mut icub = Scene::icub_cell();
    icub.pusher = Scene::staubli_cell().pusher;
    let e = err(&icub.to_toml());
    assert!(e.contains("pusher"), "{e}");
    // The iCub's schema does not drive the Staubli cell.
    let icub_schema = shipped::load("icub-right_arm_torso").unwrap();
    let e = Workcell::for_scene(&Scene::staubli_cell(), Some(&icub_schema))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("icub") && e.contains("staubli-tx90l"), "{e}");
}

#[test]
fn the_staubli_cell_pushes_the_far_box_and_inserts_with_the_gripper_down() {
    let scene = Scene::staubli_cell();
    let c = cell(&scene);
    let p = arm_pair::params();
    // Built in: the box lies beyond the inserter's reach; the pusher brings it closer.
    let plan = arm_pair::imagine_plan(&c, &scene, 1, &p).unwrap();
    assert!(plan.feasible && plan.push_mm.unwrap() > 0.0, "{plan:?}");
    let o = arm_pair::run(&c, &scene, 1, &p).unwrap();
    assert!(o.pick && o.pushed && o.insertion, "{o:?}");
    assert!(o.push_mm > 0.0);
    let a = o.arms.clone().unwrap();
    assert!(!a.collided() && a.executed_mm >= 0.0, "{a:?}");
    // An upright reach to the table keeps the true gripper pointing down.
    let q = c
        .imagine_reach(&c.inserter, &c.inserter.start, [800.0, 100.0, 40.0])
        .unwrap()
        .unwrap();
    let tilt = c.tilt_deg(&c.inserter, &q, false).unwrap();
    assert!(tilt <= arm_pair::UPRIGHT_TILT_DEG + 2.0, "tilt {tilt} deg");
    // A box far beyond both arms' pushes: imagination says so before anything moves.
    let mut far = scene.clone();
    far.fuse_box.position_mm = [1700.0, 0.0];
    let plan = arm_pair::imagine_plan(&c, &far, 1, &p).unwrap();
    assert!(!plan.feasible, "{plan:?}");
    // Random layouts: nearly all succeed, the arms never touch.
    let (mut ok, mut pushed) = (0, 0);
    let n = 20;
    for i in 0..n {
        let s = assembly::random_layout(&scene, 300 + i).unwrap();
        let o = arm_pair::run(&c, &s, i, &p).unwrap();
        ok += usize::from(o.pick && o.insertion);
        pushed += usize::from(o.pushed);
        assert!(!o.arms.unwrap().collided());
    }
    assert!(ok >= 18, "{ok} of {n}");
    assert!(pushed >= 3, "{pushed} of {n} pushed");
}

#[test]
fn pick_and_push_that_would_collide_are_run_one_after_the_other() {
    let scene = Scene::staubli_cell();
    let c = cell(&scene);
    let p = arm_pair::params();
    // The fuse next to a far box: the pusher's arm sweeps where the inserter picks.
    let mut s = scene.clone();
    s.fuse.position_mm = [1050.0, 60.0];
    s.fuse_box.position_mm = [1350.0, 60.0];
    let o = arm_pair::run(&c, &s, 1, &p).unwrap();
    let a = o.arms.clone().unwrap();
    assert!(a.predicted_together_mm < a.safety_mm, "{a:?}");
    assert_ne!(a.schedule, arm_pair::Schedule::Together);
    assert!(
        a.predicted_mm >= a.safety_mm && a.executed_mm >= 0.0,
        "{a:?}"
    );
    assert!(o.pick && o.pushed && o.insertion, "{o:?}");
}

#[test]
fn crowded_layouts_never_bring_the_arms_together() {
    // The fuse near the far box: pick and push are scheduled, a second push waits for the
    // inserter to lift clear, and the true arms never touch.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/scenes/staubli-crowded.toml");
    let scene = Scene::load(&path).unwrap();
    let c = cell(&scene);
    let p = arm_pair::params();
    let mut ok = 0;
    for i in 0..12 {
        let s = assembly::random_layout(&scene, 500 + i).unwrap();
        let o = arm_pair::run(&c, &s, i, &p).unwrap();
        let a = o.arms.clone().unwrap();
        assert!(!a.collided(), "{a:?}");
        if a.schedule == arm_pair::Schedule::Together {
            assert!(a.predicted_together_mm >= a.safety_mm, "{a:?}");
        }
        ok += usize::from(o.pick && o.insertion);
    }
    assert!(ok >= 10, "{ok} of 12");
}
