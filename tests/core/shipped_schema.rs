//! The shipped iCub schema: it loads, it is the paper's network, and it is accurate against the
//! true kinematics on fresh postures of its training volume.

use crate::common;

use bodyschema::babble::Aabb;
use bodyschema::schema::eval::evaluate;
use bodyschema::schema::shipped;
use common::*;

#[test]
fn shipped_icub_schema_matches_the_true_body() {
    let schema = shipped::load("icub-right_arm_torso").unwrap();
    assert_eq!(schema.mlp().unwrap().sizes(), vec![10, 48, 55, 3]);
    let chain = chain("icub", "right_arm_torso")
        .with_points(&["r_palm"])
        .unwrap();
    schema.check_chain(&chain).unwrap();
    // Its command line is in its metadata.
    let cmd = schema.meta.training.command.as_deref().unwrap();
    assert!(
        cmd.contains("train icub") && cmd.contains("--box-mm"),
        "{cmd}"
    );
    let volume = Aabb::new([-0.44, -0.05, -0.037], [-0.165, 0.15, 0.083]).unwrap();
    let s = evaluate(&schema, &chain, 5_000, 4242, Some(volume)).unwrap();
    // Measured at training time: test RMSE 1.035 mm (Euclidean); 1.05 mm on 20,000 fresh postures.
    assert!(s.rmse_mm < 1.2, "RMSE {} mm", s.rmse_mm);
    assert!(s.rmse_mm > 0.0 && s.max_mm < 15.0, "max {} mm", s.max_mm);
}

#[test]
fn shipped_whole_range_schema_matches_the_true_body_everywhere() {
    use bodyschema::schema::Activation;
    let schema = shipped::load("icub-right_arm_torso-whole-range").unwrap();
    assert_eq!(schema.mlp().unwrap().sizes(), vec![10, 40, 40, 40, 40, 3]);
    let acts: Vec<Activation> = schema
        .mlp()
        .unwrap()
        .layers
        .iter()
        .map(|l| l.activation)
        .collect();
    assert_eq!(acts[..4], [Activation::Sin; 4]);
    let chain = chain("icub", "right_arm_torso")
        .with_points(&["r_palm"])
        .unwrap();
    schema.check_chain(&chain).unwrap();
    let s = evaluate(&schema, &chain, 5_000, 4243, None).unwrap();
    // Measured at training time: test RMSE 0.710 mm; 0.701 mm (max 5.2) on 20,000 fresh postures.
    assert!(s.rmse_mm < 0.8, "RMSE {} mm", s.rmse_mm);
    assert!(s.max_mm < 8.0, "max {} mm", s.max_mm);
}

#[test]
fn shipped_sin3_schema_is_within_half_a_millimetre_in_its_box() {
    use bodyschema::schema::Activation;
    let schema = shipped::load("icub-right_arm_torso-sin3").unwrap();
    assert_eq!(schema.mlp().unwrap().sizes(), vec![10, 40, 40, 40, 3]);
    let acts: Vec<Activation> = schema
        .mlp()
        .unwrap()
        .layers
        .iter()
        .map(|l| l.activation)
        .collect();
    assert_eq!(acts[..3], [Activation::Sin; 3]);
    let chain = chain("icub", "right_arm_torso")
        .with_points(&["r_palm"])
        .unwrap();
    schema.check_chain(&chain).unwrap();
    let volume = Aabb::new([-0.44, -0.05, -0.037], [-0.165, 0.15, 0.083]).unwrap();
    let s = evaluate(&schema, &chain, 5_000, 4244, Some(volume)).unwrap();
    // Measured at training time: test RMSE 0.494 mm; 0.491 mm on 20,000 fresh postures.
    assert!(s.rmse_mm < 0.55, "RMSE {} mm", s.rmse_mm);
    assert!(s.max_mm < 10.0, "max {} mm", s.max_mm);
}

#[test]
fn unknown_shipped_schema_is_an_error() {
    let e = shipped::load("nao").unwrap_err().to_string();
    assert!(
        e.contains("'nao'") && e.contains("icub-right_arm_torso"),
        "{e}"
    );
}

#[test]
fn right_arm_schema_drives_the_left_arm_by_the_mirror_rule() {
    use bodyschema::schema::mirror::MirroredSchema;
    use nalgebra::DMatrix;
    let right = shipped::load("icub-right_arm_torso").unwrap();
    let icub = bodyschema::kinematics::builtin::load("icub").unwrap();
    let m = MirroredSchema::other_arm(right.clone(), &icub).unwrap();
    let left = chain("icub", "left_arm_torso")
        .with_points(&["l_palm"])
        .unwrap();
    assert_eq!(m.joints, left.joint_names().collect::<Vec<_>>());
    assert_eq!(m.schema.meta.outputs, ["l_palm_x", "l_palm_y", "l_palm_z"]);
    let right_chain = chain("icub", "right_arm_torso")
        .with_points(&["r_palm"])
        .unwrap();
    let mut nws = right.mlp().unwrap().workspace();
    let mut ws = left.workspace();
    let mut rws = right_chain.workspace();
    let (mut buf, mut xm, mut xr, mut xl, mut xt) =
        ([0.0; 10], [0.0; 3], [0.0; 3], [0.0; 3], [0.0; 3]);
    let mut jm = DMatrix::zeros(3, 10);
    let mut jl = DMatrix::zeros(3, 10);
    let mut rng = rng(8);
    let (mut mirrored_sq, mut right_sq, mut jac_err) = (0.0, 0.0, 0.0f64);
    let n = 2000;
    for _ in 0..n {
        // Mirror of a right-arm posture in the schema's training volume.
        let mut qr = random_posture(&right_chain, &mut rng);
        right_chain.positions(&mut rws, &qr, &mut xt).unwrap();
        while !(-0.44..=-0.165).contains(&xt[0])
            || !(-0.05..=0.15).contains(&xt[1])
            || !(-0.037..=0.083).contains(&xt[2])
        {
            qr = random_posture(&right_chain, &mut rng);
            right_chain.positions(&mut rws, &qr, &mut xt).unwrap();
        }
        let mut ql = qr.clone();
        ql[1] = -ql[1];
        ql[2] = -ql[2];
        m.jacobian(&mut nws, &ql, &mut buf, &mut xm, &mut jm)
            .unwrap();
        left.jacobian(&mut ws, &ql, &mut xl, &mut jl).unwrap();
        right.mlp().unwrap().forward(&mut nws, &qr, &mut xr);
        mirrored_sq += (0..3).map(|k| (xm[k] - xl[k]).powi(2)).sum::<f64>();
        right_sq += (0..3).map(|k| (xr[k] - xt[k]).powi(2)).sum::<f64>();
        jac_err = jac_err.max((&jm - &jl).norm() / jl.norm());
        // The mirrored forward pass agrees with the mirrored Jacobian pass.
        let mut xf = [0.0; 3];
        m.forward(&mut nws, &ql, &mut buf, &mut xf).unwrap();
        assert_eq!(xf, xm);
    }
    let (mirrored, on_right) = (
        (mirrored_sq / n as f64).sqrt(),
        (right_sq / n as f64).sqrt(),
    );
    // The left arm is driven exactly as well as the right arm the schema was learnt on.
    assert!(
        (mirrored - on_right).abs() < 1e-9,
        "left {mirrored} m vs right {on_right} m"
    );
    assert!(mirrored < 1.3e-3, "left-arm RMSE {} mm", mirrored * 1e3);
    assert!(jac_err < 0.2, "Jacobian relative error {jac_err}");
}

#[test]
fn a_schema_knows_the_box_it_was_learnt_in() {
    // The reach report's imagined restarts start where the schema was learnt: inside the box
    // for a box schema, anywhere for a whole-range one.
    use bodyschema::schema::eval::training_box;
    let b = training_box(&shipped::load("icub-right_arm_torso").unwrap())
        .unwrap()
        .expect("the box schema was learnt in a box");
    let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
    assert!(close(b.min[0], -0.44) && close(b.max[0], -0.165), "{b:?}");
    assert!(close(b.min[2], -0.037) && close(b.max[2], 0.083), "{b:?}");
    let whole = shipped::load("icub-right_arm_torso-whole-range").unwrap();
    assert!(training_box(&whole).unwrap().is_none());
}
