//! The acting layer: distances against brute force, virtual paths, perception, the alignment
//! loop and bump paths over obstacles, on small sets.

use crate::common;

use bodyschema::kinematics::{Chain, builtin};
use bodyschema::pmp::preset::{self, Arms, ArmsAdmittance, Knowledge};
use bodyschema::pmp::*;
use bodyschema::schema::shipped;
use bodyschema::tasks::align::{AlignParams, AlignRig};
use bodyschema::tasks::avoid::{self, AvoidParams};
use bodyschema::tasks::geometry::*;
use bodyschema::tasks::perception::{Eye, PerceptionParams};
use rand::RngExt;

fn shapes() -> Vec<Shape> {
    vec![
        Shape::Box {
            center_mm: [10.0, -5.0, 3.0],
            size_mm: [30.0, 20.0, 40.0],
        },
        Shape::Sphere {
            center_mm: [-20.0, 15.0, 0.0],
            radius_mm: 12.0,
        },
        Shape::Cylinder {
            base_mm: [5.0, 30.0, -10.0],
            radius_mm: 8.0,
            height_mm: 25.0,
        },
    ]
}

#[test]
fn signed_distances_are_exact_on_probes_and_segment_bounds_are_certified() {
    let b = &shapes()[0];
    assert!(
        (b.distance([10.0, -5.0, 3.0]) + 10.0).abs() < 1e-12,
        "centre: −half the thinnest"
    );
    assert!((b.distance([40.0, -5.0, 3.0]) - 15.0).abs() < 1e-12);
    assert!(
        (b.distance([25.0 + 3.0, 5.0 + 4.0, 3.0]) - 5.0).abs() < 1e-12,
        "edge: 3-4-5"
    );
    let c = &shapes()[2];
    assert!(
        (c.distance([5.0, 30.0, 20.0]) - 5.0).abs() < 1e-12,
        "above the top"
    );
    assert!((c.distance([5.0, 40.0, 0.0]) - 2.0).abs() < 1e-12, "beside");
    let mut r = common::rng(4);
    for s in shapes() {
        for _ in 0..200 {
            let p =
                |r: &mut rand_chacha::ChaCha8Rng| [0, 1, 2].map(|_| r.random_range(-60.0..60.0));
            let (a, b) = (p(&mut r), p(&mut r));
            let bound = s.segment_distance(a, b, 1.0);
            let brute = (0..=20_000)
                .map(|i| s.distance(lerp(a, b, i as f64 / 20_000.0)))
                .fold(f64::INFINITY, f64::min);
            assert!(bound <= brute + 1e-9, "{s:?}: bound {bound} above {brute}");
            assert!(
                brute - bound <= 0.6,
                "{s:?}: bound {bound} too loose ({brute})"
            );
        }
    }
}

#[test]
fn segment_segment_distance_equals_brute_force() {
    let mut r = common::rng(9);
    for _ in 0..300 {
        let p = |r: &mut rand_chacha::ChaCha8Rng| [0, 1, 2].map(|_| r.random_range(-50.0..50.0));
        let (a, b, c, d) = (p(&mut r), p(&mut r), p(&mut r), p(&mut r));
        let exact = segment_segment_distance(a, b, c, d);
        let n = 400;
        let mut brute = f64::INFINITY;
        for i in 0..=n {
            let x = lerp(a, b, i as f64 / n as f64);
            brute = brute.min(point_segment_distance(x, c, d));
        }
        assert!(
            exact <= brute + 1e-9 && brute - exact < 0.3,
            "{exact} vs {brute}"
        );
    }
    // Parallel and degenerate segments.
    let d = segment_segment_distance(
        [0.0; 3],
        [10.0, 0.0, 0.0],
        [0.0, 3.0, 0.0],
        [10.0, 3.0, 0.0],
    );
    assert!((d - 3.0).abs() < 1e-12);
    let d = segment_segment_distance([1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [0.0; 3], [0.0; 3]);
    assert!((d - 3f64.sqrt()).abs() < 1e-12);
}

#[test]
fn virtual_paths_start_and_end_where_they_should_and_bumps_peak_where_placed() {
    let (s, g) = ([0.0, 0.0, 0.0], [200.0, 0.0, 0.0]);
    let p = VirtualPath::bump(50.0, [0.0, 0.0, 1.0], 0.3).unwrap();
    assert_eq!(p.point(s, g, 0.0), s);
    let end = p.point(s, g, 1.0);
    assert!(dist(end, g) < 1e-12);
    let top = p.point(s, g, 0.3);
    assert!((top[2] - 50.0).abs() < 1e-12 && (top[0] - 60.0).abs() < 1e-12);
    // Composition: a straight leg to a waypoint, then a bump to the goal.
    let composed = VirtualPath {
        legs: vec![
            Leg::straight(Some([100.0, 100.0, 0.0])),
            Leg {
                to: None,
                bump_mm: 30.0,
                up: [0.0, 0.0, 1.0],
                peak: 0.5,
            },
        ],
    };
    composed.validate().unwrap();
    let half = composed.point(s, g, 0.5);
    assert!(
        dist(half, [100.0, 100.0, 0.0]) < 1e-9,
        "the waypoint at half (equal legs)"
    );
    assert!((composed.point(s, g, 0.75)[2] - 30.0).abs() < 1e-9);
    // Bad paths are refused.
    assert!(VirtualPath::bump(10.0, [0.0, 0.0, 2.0], 0.5).is_err());
    assert!(VirtualPath::bump(-1.0, [0.0, 0.0, 1.0], 0.5).is_err());
    assert!(VirtualPath::bump(10.0, [0.0, 0.0, 1.0], 1.0).is_err());
}

#[test]
fn the_shared_bias_cancels_between_nearby_objects_and_the_noise_is_as_set() {
    let params = PerceptionParams {
        bias_mm: 15.0,
        bias_gradient: 0.01,
        noise_mm: 2.0,
    };
    let mut eye = Eye::new(&params, [0.0; 3], 3).unwrap();
    let b = eye.bias([0.0; 3]);
    assert!((norm(b) - 15.0).abs() < 1e-9);
    let near = eye.bias([30.0, 0.0, 0.0]);
    assert!(
        dist(b, near) < 0.01 * 30.0 * 3.0,
        "nearby objects share the bias"
    );
    let n = 20_000;
    let mut sq = [0.0; 3];
    for _ in 0..n {
        let s = eye.see([0.0; 3]);
        for k in 0..3 {
            sq[k] += (s[k] - b[k]).powi(2);
        }
    }
    for v in sq {
        assert!(((v / n as f64).sqrt() - 2.0).abs() < 0.05);
    }
    assert!(
        Eye::new(
            &PerceptionParams {
                noise_mm: -1.0,
                ..params
            },
            [0.0; 3],
            1
        )
        .is_err()
    );
}

fn right_arm_twin() -> (preset::Twin, Chain) {
    let model = builtin::load("icub").unwrap();
    let schema = shipped::load("icub-right_arm_torso").unwrap();
    let twin = preset::two_arms_twin(
        &model,
        Arms::Right,
        &Knowledge::Schema(Box::new(schema)),
        ArmsAdmittance::default(),
        true,
        &[],
    )
    .unwrap();
    let hand = Chain::named(model, "right_arm_torso")
        .unwrap()
        .with_points(&["r_palm"])
        .unwrap();
    (twin, hand)
}

/// A posture with the palm at `x` (mm), reached through the schema from the preset start.
fn posture_at(twin: &preset::Twin, x: [f64; 3]) -> Vec<f64> {
    let net = &twin.body;
    let fields = Fields {
        attractors: vec![Attractor::new(net, "r_palm", x, Stiffness::Isotropic(1.0)).unwrap()],
        joint: JointField::default(),
    };
    let mut r = Relaxation::new(net);
    let s = r
        .relax(
            &fields,
            &preset::icub_start(net),
            &RelaxParams::default(),
            None,
        )
        .unwrap();
    assert_eq!(s.verdict, Verdict::Reached);
    r.posture().to_vec()
}

#[test]
fn the_alignment_loop_brings_the_true_fuse_over_the_hole_despite_bias_and_noise() {
    let (twin, hand) = right_arm_twin();
    let q0 = posture_at(&twin, [-330.0, 20.0, 30.0]);
    let rig = AlignRig {
        body: &twin.body,
        hand: &hand,
        grasp_mm: AlignRig::grasp_below(&hand, &twin.body, &q0, 40.0).unwrap(),
        upright: None,
    };
    let perception = PerceptionParams::default();
    let mut ok = 0;
    let trials = 40;
    let mut plain_ok = 0;
    for t in 0..trials {
        let hole = [
            -300.0 + (t % 5) as f64 * 15.0,
            60.0 + (t % 3) as f64 * 20.0,
            -35.0,
        ];
        for pool in [true, false] {
            let mut eye = Eye::new(&perception, [-300.0, 60.0, 0.0], 100 + t).unwrap();
            let params = AlignParams {
                pool,
                ..Default::default()
            };
            let o = rig
                .align(&q0, hole, &mut eye, perception.noise_mm, &params)
                .unwrap();
            // The first look is far off; the loop ends within a few loops.
            assert!(o.loops[0].true_distance_mm > 30.0);
            assert!(o.loops.len() <= params.max_loops);
            if o.true_error_mm <= 5.0 {
                if pool {
                    ok += 1;
                } else {
                    plain_ok += 1;
                }
            }
            // Joint limits are never crossed.
            twin.body.check_posture(&o.q).unwrap();
        }
    }
    assert!(ok >= trials - 1, "pooled: {ok} of {trials} within 5 mm");
    assert!(
        plain_ok < ok,
        "pooling beats single looks ({plain_ok} vs {ok})"
    );
}

#[test]
fn a_bump_path_carries_the_palm_over_an_obstacle_the_straight_path_would_hit() {
    let (twin, _) = right_arm_twin();
    let (start, goal) = ([-380.0, 40.0, -20.0], [-200.0, 60.0, -20.0]);
    let obstacle = Shape::Box {
        center_mm: [-290.0, 50.0, -45.0],
        size_mm: [40.0, 40.0, 30.0],
    };
    let obstacles = vec![obstacle];
    let params = AvoidParams::default();
    let line: Vec<[f64; 3]> = (0..=50)
        .map(|i| lerp(start, goal, i as f64 / 50.0))
        .collect();
    assert!(avoid::polyline_clearance(&line, &obstacles, params.hand_radius_mm) < 0.0);
    let plan = avoid::plan(start, goal, &obstacles, &params)
        .unwrap()
        .unwrap();
    let h = plan.path.legs[0].bump_mm;
    assert!(h > 0.0 && h < params.max_bump_mm, "a bump of {h} mm");
    assert!(
        (plan.clearance_mm - params.margin_mm).abs() < 0.5,
        "the lowest clearing bump"
    );
    let q0 = posture_at(&twin, start);
    let relax = RelaxParams {
        steps: 100,
        ..Default::default()
    };
    let ex = avoid::execute(
        &twin.body,
        &twin.truth,
        "r_palm",
        &q0,
        goal,
        &plan.path,
        &obstacles,
        params.hand_radius_mm,
        &JointField::default(),
        &relax,
    )
    .unwrap();
    assert!(
        ex.true_clearance_mm > 0.0,
        "clearance {}",
        ex.true_clearance_mm
    );
    assert!(ex.final_error_mm < 5.0, "final {}", ex.final_error_mm);
    assert!(ex.model_residual_mm < 1.0);
    // The motion ends at tau, and the palm rose over the obstacle.
    assert_eq!(*ex.trajectory.t.last().unwrap(), relax.time_base.duration());
    let top = ex.true_path.iter().map(|p| p[2]).fold(f64::MIN, f64::max);
    assert!(top > obstacles[0].top() + params.hand_radius_mm);
    // A goal inside an obstacle has no path.
    assert!(
        avoid::plan(start, [-290.0, 50.0, -45.0], &obstacles, &params)
            .unwrap()
            .is_none()
    );
}

#[test]
fn scenes_parse_validate_and_round_trip() {
    use bodyschema::tasks::scene::Scene;
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/scenes/icub-fuse-box.toml"),
    )
    .unwrap();
    let s = Scene::parse(&text).unwrap();
    assert_eq!(s.obstacle.len(), 1);
    assert_eq!(Scene::parse(&s.to_toml()).unwrap(), s);
    let builtin = Scene::icub_cell();
    assert_eq!(Scene::parse(&builtin.to_toml()).unwrap(), builtin);
    // Bad scenes name what is wrong.
    for (bad, want) in [
        (
            text.replace("hole_diameter_mm = 25.0", "hole_diameter_mm = 10.0"),
            "hole_diameter_mm",
        ),
        (
            text.replace("noise_mm = 2.0", "noise_mm = -2.0"),
            "noise_mm",
        ),
        (
            text.replace("radius_mm = 15.0", "radius_mm = 0.0"),
            "obstacle[0]",
        ),
        (
            text.replace("format = \"bodyschema-scene/1\"", "format = \"x\""),
            "format",
        ),
        (text.replace("[fuse]", "[fuse]\ncolour = \"red\""), "colour"),
        (
            text.replace("box_y_mm = [-85.0, 80.0]", "box_y_mm = [80.0, -85.0]"),
            "box_y_mm",
        ),
    ] {
        let e = Scene::parse(&bad).unwrap_err().to_string();
        assert!(e.contains(want), "{want}: {e}");
    }
}

#[test]
fn the_assembly_picks_pushes_when_needed_and_inserts_on_most_layouts() {
    use bodyschema::tasks::assembly::{self, AssemblyParams, Cell};
    use bodyschema::tasks::scene::Scene;
    let model = builtin::load("icub").unwrap();
    let schema = shipped::load("icub-right_arm_torso").unwrap();
    let cell = Cell::icub(&model, &Knowledge::Schema(Box::new(schema))).unwrap();
    let scene = Scene::icub_cell();
    let p = AssemblyParams::default();
    // The built-in layout: the box is out of the right hand's reach, so it is pushed.
    let o = assembly::run(&cell, &scene, 3, &p).unwrap();
    assert!(o.pick && o.pushed && o.insertion, "{o:?}");
    assert!(o.push_mm > 0.0);
    let clearance = 0.5 * (scene.fuse_box.hole_diameter_mm - scene.fuse.diameter_mm);
    assert!(o.insertion_error_mm <= clearance);
    // Imagination alone, before anything moves, plans the push and predicts success.
    let plan = assembly::imagine_plan(&cell, &scene, 3, &p).unwrap();
    assert!(
        plan.feasible && plan.pick_reachable && plan.push_reachable,
        "{plan:?}"
    );
    assert!(plan.push_mm.unwrap() > 0.0);
    // A box far out of both hands' learnt volumes: no push helps, and imagination says so.
    let mut far = scene.clone();
    far.fuse_box.position_mm = [-300.0, -400.0];
    let plan = assembly::imagine_plan(&cell, &far, 3, &p).unwrap();
    assert!(!plan.feasible, "{plan:?}");
    let o = assembly::run(&cell, &far, 3, &p).unwrap();
    assert!(
        !o.insertion && o.failure.unwrap().stage == bodyschema::tasks::assembly::Stage::Imagination
    );
    let mut ok = 0;
    let n = 30;
    for i in 0..n {
        let s = assembly::random_layout(&scene, 100 + i).unwrap();
        let o = assembly::run(&cell, &s, i, &p).unwrap();
        if o.pick && o.insertion {
            ok += 1;
        }
        // A failed trial says why, at the stage it stopped; a picked fuse is not a pick failure.
        assert_eq!(o.pick && o.insertion, o.failure.is_none(), "{o:?}");
        if let Some(f) = &o.failure {
            assert!(
                !(o.pick && f.stage == bodyschema::tasks::assembly::Stage::Pick),
                "{f}"
            );
            assert!(f.to_string().starts_with(&f.stage.to_string()), "{f}");
        }
        // The flag the reports count is the push the steps name.
        let named = o
            .steps
            .iter()
            .any(|s| s.name.ends_with("(torso recruited)"));
        assert_eq!(o.torso_recruited, named);
    }
    // The full run is 97.6 % over 1,000 layouts (`bodyschema task --trials 1000`); 30 here.
    assert!(ok >= n * 4 / 5, "{ok} of {n} assembled");
}

#[test]
fn chi3_quantiles_match_the_tables() {
    // χ₃ (Maxwell) quantiles: 0.5 → 1.5382, 0.95 → 2.7955, 0.99 → 3.3682.
    use bodyschema::tasks::align::chi3_quantile;
    assert!((chi3_quantile(0.5) - 1.5382).abs() < 1e-3);
    assert!((chi3_quantile(0.95) - 2.7955).abs() < 1e-3);
    assert!((chi3_quantile(0.99) - 3.3682).abs() < 1e-3);
}
