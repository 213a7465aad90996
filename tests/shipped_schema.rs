//! The shipped iCub schema: it loads, it is the paper's network, and it is accurate against the
//! true kinematics on fresh postures of its training volume.

mod common;

use bodyschema::babble::Aabb;
use bodyschema::schema::eval::evaluate;
use bodyschema::schema::shipped;
use common::*;

#[test]
fn shipped_icub_schema_matches_the_true_body() {
    let schema = shipped::load("icub-right_arm_torso").unwrap();
    assert_eq!(schema.network.sizes(), vec![10, 48, 55, 3]);
    let chain = chain("icub", "right_arm_torso")
        .with_points(&["r_palm"])
        .unwrap();
    schema.check_chain(&chain).unwrap();
    // Its command line is in its metadata.
    let cmd = schema.meta.training["command"].as_str().unwrap();
    assert!(
        cmd.contains("train icub") && cmd.contains("--box-mm"),
        "{cmd}"
    );
    let volume = Aabb::new([-0.44, -0.05, -0.037], [-0.165, 0.15, 0.083]).unwrap();
    let s = evaluate(&schema, &chain, 5_000, 4242, Some(volume)).unwrap();
    // Measured at training time: test RMSE 1.62 mm (Euclidean).
    assert!(s.rmse_mm < 1.8, "RMSE {} mm", s.rmse_mm);
    assert!(s.rmse_mm > 0.0 && s.max_mm < 30.0, "max {} mm", s.max_mm);
}

#[test]
fn unknown_shipped_schema_is_an_error() {
    let e = shipped::load("nao").unwrap_err().to_string();
    assert!(
        e.contains("'nao'") && e.contains("icub-right_arm_torso"),
        "{e}"
    );
}
