//! The kinematic-chain schema: exact Jacobians, fits that recover a known body, its file, and
//! PMP through it (one arm and the other by the mirror rule).

use crate::common;

use std::sync::Arc;

use bodyschema::babble::{BabbleParams, babble};
use bodyschema::kinematics::{Chain, urdf};
use bodyschema::pmp::preset::{self, Arms, ArmsAdmittance, Knowledge};
use bodyschema::pmp::{Attractor, Fields, JointField, RelaxParams, Relaxation, Stiffness, Verdict};
use bodyschema::schema::chain_fit::ChainFitParams;
use bodyschema::schema::eval::evaluate;
use bodyschema::schema::fit::{fit_chain_schema, meta_for};
use bodyschema::schema::{ChainSchema, EffectorUnit, JointUnit, Schema, SchemaMap, UnitKind};
use common::{chain, finite_difference_jacobian, random_posture, rng};
use nalgebra::Vector3;
use rand::RngExt;

/// A random chain schema with a prismatic unit and two points carried by different joints.
fn random_chain_schema(seed: u64) -> ChainSchema {
    let mut r = rng(seed);
    let mut v = || {
        Vector3::new(
            r.random::<f64>() - 0.5,
            r.random::<f64>() - 0.5,
            r.random::<f64>() - 0.5,
        )
    };
    let kinds = [
        UnitKind::Revolute,
        UnitKind::Revolute,
        UnitKind::Prismatic,
        UnitKind::Revolute,
        UnitKind::Revolute,
    ];
    let joints = kinds
        .iter()
        .map(|&kind| JointUnit {
            kind,
            axis: v().normalize(),
            point: if kind == UnitKind::Revolute {
                v()
            } else {
                Vector3::zeros()
            },
        })
        .collect();
    ChainSchema {
        joints,
        effectors: vec![
            EffectorUnit {
                point: v(),
                moved_by: 5,
            },
            EffectorUnit {
                point: v(),
                moved_by: 3,
            },
        ],
    }
}

#[test]
fn chain_schema_jacobian_equals_finite_differences() {
    for seed in 0..5 {
        let s = random_chain_schema(seed);
        let mut ws = s.workspace();
        let mut r = rng(100 + seed);
        let q: Vec<f64> = (0..s.dof())
            .map(|_| 4.0 * r.random::<f64>() - 2.0)
            .collect();
        let (n, m) = (s.dof(), s.n_outputs());
        let mut x = vec![0.0; m];
        let mut jac = vec![0.0; m * n];
        s.jacobian(&mut ws, &q, &mut x, &mut jac);
        let fd = finite_difference_jacobian(|q, out| s.forward(&mut ws, q, out), &q, m, 1e-6);
        for r in 0..m {
            for c in 0..n {
                let (a, b) = (jac[r * n + c], fd[(r, c)]);
                assert!(
                    (a - b).abs() < 1e-8,
                    "J[{r},{c}] {a} vs finite difference {b}"
                );
            }
        }
        // The second point rides on the first three joints only.
        for c in 3..n {
            for r in 3..6 {
                assert_eq!(jac[r * n + c], 0.0);
            }
        }
    }
}

#[test]
fn parameter_jacobian_equals_finite_differences_along_the_fit_s_moves() {
    let s = random_chain_schema(7);
    let mut ws = s.workspace();
    let q = [0.3, -1.1, 0.05, 2.0, -0.4];
    let m = s.n_outputs();
    let np = s.n_params();
    let mut x = vec![0.0; m];
    let mut dp = vec![0.0; m * np];
    s.param_jacobian(&mut ws, &q, &mut x, &mut dp);
    let p0 = s.params();
    // The fit adds a step to the numbers and renormalises the axes: differentiate that map.
    let fd = finite_difference_jacobian(
        |p, out| {
            let mut t = s.clone();
            t.set_params(p);
            t.forward(&mut t.workspace(), &q, out);
        },
        &p0,
        m,
        1e-6,
    );
    for r in 0..m {
        for c in 0..np {
            let (a, b) = (dp[r * np + c], fd[(r, c)]);
            assert!(
                (a - b).abs() < 1e-7,
                "dx[{r}]/dp[{c}] {a} vs finite difference {b}"
            );
        }
    }
}

#[test]
fn the_description_as_a_chain_schema_is_the_body() {
    for (robot, name) in [("icub", "right_arm_torso"), ("staubli-tx90l", "arm")] {
        let c = chain(robot, name);
        let s = ChainSchema::of_chain(&c).unwrap();
        // The wrist point is not moved by the wrist joints.
        if robot == "icub" {
            assert_eq!(s.effectors[0].moved_by, 10);
            assert!(s.effectors[1].moved_by < 10);
        }
        let mut ws = s.workspace();
        let mut r = rng(3);
        for _ in 0..200 {
            let q = random_posture(&c, &mut r);
            let mut x = vec![0.0; c.n_outputs()];
            s.forward(&mut ws, &q, &mut x);
            let t = common::positions(&c, &q);
            for (a, b) in x.iter().zip(&t) {
                assert!((a - b).abs() < 1e-12, "{robot}: {a} vs {b}");
            }
        }
    }
}

fn fit(
    data: &bodyschema::babble::Dataset,
    c: &Chain,
) -> (Schema, bodyschema::schema::chain_fit::ChainFit) {
    fit_chain_schema(
        data,
        Some(c),
        false,
        &ChainFitParams::default(),
        &mut |_, _| true,
    )
    .unwrap()
}

fn babbled(c: &Chain, samples: usize, noise_mm: f64, seed: u64) -> bodyschema::babble::Dataset {
    babble(
        c,
        &BabbleParams {
            samples,
            seed,
            noise_mm,
            ..BabbleParams::default()
        },
    )
    .unwrap()
}

#[test]
fn a_noiseless_fit_recovers_the_forward_kinematics() {
    let c = chain("staubli-tx90l", "arm");
    let data = babbled(&c, 300, 0.0, 1);
    let (schema, fit) = fit(&data, &c);
    assert!(fit.train_rmse_mm < 1e-3, "train {} mm", fit.train_rmse_mm);
    // Fresh postures over the whole joint range, against the true body: 1e-6 m.
    let e = evaluate(&schema, &c, 2000, 99, None).unwrap();
    assert!(e.max_mm < 1e-3, "max error {} mm", e.max_mm);
}

#[test]
fn a_warm_start_from_the_description_is_the_fit_at_once() {
    let c = chain("icub", "right_arm_torso")
        .with_points(&["r_palm"])
        .unwrap();
    let data = babbled(&c, 200, 0.0, 2);
    let params = ChainFitParams {
        starts: 1,
        ..ChainFitParams::default()
    };
    let (_, fit) = fit_chain_schema(&data, Some(&c), true, &params, &mut |_, _| true).unwrap();
    let warm = &fit.starts[0];
    assert!(warm.train_rmse_mm.unwrap() < 1e-9, "{warm:?}");
    assert!(warm.iterations <= 3, "{warm:?}");
}

const PLANAR: &str = r#"<robot name="planar">
  <link name="base"/><link name="upper"/><link name="fore"/><link name="hand"/>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <origin xyz="0.1 0.2 0.05"/><axis xyz="0 0 1"/><limit lower="-2.5" upper="2.5" effort="1" velocity="1"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 0 1"/><limit lower="-2.5" upper="2.5" effort="1" velocity="1"/></joint>
  <joint name="tip" type="fixed"><parent link="fore"/><child link="hand"/><origin xyz="0.25 0 0"/></joint>
</robot>"#;

#[test]
fn the_learnt_axes_of_a_planar_arm_are_its_axes() {
    let model = Arc::new(urdf::load_str(PLANAR, "planar.urdf", "base", &["hand"]).unwrap());
    let name = model.chains[0].name.clone();
    let c = Chain::named(model, &name).unwrap();
    let data = babbled(&c, 200, 0.0, 3);
    let (schema, fit) = fit(&data, &c);
    assert!(fit.train_rmse_mm < 1e-3, "{:?}", fit.starts);
    let SchemaMap::Chain(s) = &schema.map else {
        panic!("a chain schema")
    };
    let truth = ChainSchema::of_chain(&c).unwrap();
    for i in 0..2 {
        let (a, t) = (s.joints[i].axis, truth.joints[i].axis);
        let sign = a.dot(&t).signum();
        assert!((a * sign - t).norm() < 1e-6, "axis {i}: {a} vs {t}");
        // The same line: moments agree (with the axis's sign).
        let (ma, mt) = (s.axis_moment(i) * sign, truth.axis_moment(i));
        assert!(
            (ma - mt).norm() < 1e-6,
            "axis {i} line: moment {ma} vs {mt}"
        );
    }
}

#[test]
fn a_chain_schema_drives_pmp_to_a_goal_and_through_the_mirror_rule() {
    let model = bodyschema::kinematics::builtin::load("icub").unwrap();
    let c = Chain::named(model.clone(), "right_arm_torso")
        .unwrap()
        .with_points(&["r_palm"])
        .unwrap();
    let data = babbled(&c, 500, 0.0, 4);
    let (schema, _) = fit(&data, &c);
    let knowledge = Knowledge::Schema(Box::new(schema));
    let mut r = rng(11);
    for arms in [Arms::Right, Arms::Left] {
        let twin = preset::two_arms_twin(
            &model,
            arms,
            &knowledge,
            ArmsAdmittance::default(),
            true,
            &[],
        )
        .unwrap();
        let net = &twin.body;
        let point = net.points[0].clone();
        assert!(point.ends_with("palm"), "{point}");
        let q0 = preset::icub_start(net);
        let mut relax = Relaxation::new(net);
        for _ in 0..5 {
            // A target the true body reaches from a posture near the start.
            let q: Vec<f64> = q0
                .iter()
                .zip(&net.limits)
                .map(|(v, l)| (v + 0.6 * (r.random::<f64>() - 0.5)).clamp(l.min, l.max))
                .collect();
            let t = twin.true_positions(&q, &[0]).unwrap();
            let target = [t[0], t[1], t[2]];
            let fields = Fields {
                attractors: vec![
                    Attractor::new(net, &point, target, Stiffness::Isotropic(1.0)).unwrap(),
                ],
                joint: JointField::default(),
            };
            let s = relax
                .relax(&fields, &q0, &RelaxParams::default(), None)
                .unwrap();
            assert_eq!(s.verdict, Verdict::Reached, "{arms:?} {target:?}");
            let x = twin.true_positions(relax.posture(), &[0]).unwrap();
            let d = ((x[0] - t[0]).powi(2) + (x[1] - t[1]).powi(2) + (x[2] - t[2]).powi(2)).sqrt();
            assert!(d < 0.5, "{arms:?}: the true palm ends {d} mm from the goal");
        }
    }
}

#[test]
fn a_schema_of_another_robot_or_version_is_refused() {
    let c = chain("icub", "right_arm_torso")
        .with_points(&["r_palm"])
        .unwrap();
    let s = ChainSchema::of_chain(&c).unwrap();
    let data = babbled(&c, 10, 0.0, 5);
    let schema = Schema {
        map: SchemaMap::Chain(s),
        meta: meta_for(&data),
    };
    let v2 = bodyschema::kinematics::builtin::load("icub-v2").unwrap();
    let e = preset::two_arms(
        &v2,
        Arms::Right,
        &Knowledge::Schema(Box::new(schema.clone())),
        ArmsAdmittance::default(),
        true,
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("'icub'") && e.contains("'icub-v2'"), "{e}");
    let c2 = Chain::named(v2, "right_arm_torso")
        .unwrap()
        .with_points(&["r_palm"])
        .unwrap();
    let e = preset::single_chain(&c2, &Knowledge::Schema(Box::new(schema)), 1.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("'icub'") && e.contains("'icub-v2'"), "{e}");
}

#[test]
fn chain_schema_files_round_trip_and_bad_ones_name_the_field() {
    let c = chain("icub", "right_arm_torso");
    let data = babbled(&c, 10, 0.0, 6);
    let schema = Schema {
        map: SchemaMap::Chain(ChainSchema::of_chain(&c).unwrap()),
        meta: meta_for(&data),
    };
    let bytes = schema.to_bytes(&[], &[]).unwrap();
    let back = Schema::from_bytes(&bytes, "s.safetensors").unwrap();
    assert_eq!(back, schema);
    // One kind where the other is needed: the message names both.
    let e = back.mlp().unwrap_err().to_string();
    assert!(e.contains("kinematic-chain") && e.contains("MLP"), "{e}");

    let broken = |edit: &dyn Fn(&mut ChainSchema), meta: &[(&str, String)]| -> String {
        let mut s = schema.clone();
        if let SchemaMap::Chain(c) = &mut s.map {
            edit(c);
        }
        let b = s.to_bytes(&[], meta).unwrap();
        Schema::from_bytes(&b, "bad.safetensors")
            .unwrap_err()
            .to_string()
    };
    let e = broken(&|c| c.joints[2].axis *= 2.0, &[]);
    assert!(
        e.contains("bad.safetensors") && e.contains("joint 2") && e.contains("axis"),
        "{e}"
    );
    let e = broken(&|c| c.effectors[1].moved_by = 11, &[]);
    assert!(e.contains("effector 1") && e.contains("11"), "{e}");
    let e = broken(&|c| c.joints[0].point.x = f64::NAN, &[]);
    assert!(e.contains("joint 0") && e.contains("finite"), "{e}");
    let e = broken(
        &|_| {},
        &[(
            "chain_schema",
            "{\"joint_kinds\": [\"revolute\"], \"moved_by\": [1, 1]}".into(),
        )],
    );
    assert!(
        e.contains("chain_schema") && e.contains("1 joint kinds"),
        "{e}"
    );
    let e = broken(
        &|_| {},
        &[("chain_schema", "{\"joint_kinds\": \"x\"}".into())],
    );
    assert!(e.contains("chain_schema"), "{e}");
    let e = broken(&|_| {}, &[("format", "bodyschema-chain-schema/9".into())]);
    assert!(
        e.contains("bodyschema-chain-schema/9") && e.contains("bodyschema-schema/1"),
        "{e}"
    );
    // A tensor of the wrong shape.
    let mut short = schema.clone();
    if let SchemaMap::Chain(c) = &mut short.map {
        c.effectors.pop();
    }
    let b = short
        .to_bytes(
            &[],
            &[(
                "chain_schema",
                serde_json::json!({"joint_kinds": vec!["revolute"; 10], "moved_by": [10, 7]})
                    .to_string(),
            )],
        )
        .unwrap();
    let e = Schema::from_bytes(&b, "bad.safetensors")
        .unwrap_err()
        .to_string();
    assert!(e.contains("effector.point") && e.contains("shape"), "{e}");
}
