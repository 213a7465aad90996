//! The ROS 2 node's learnt frames without DDS: which frames each body model gives, and where.
#![cfg(feature = "ros2")]

use bodyschema::body::Body;
use bodyschema::ros2::msg::Time;
use bodyschema::ros2::tf::{LearntFrames, check_prefix};

/// Base → upper → fore → tool0 (fixed), with a sensor fixed to the base and a finger off the
/// chain.
const ARM: &str = r#"<robot name="arm">
  <link name="base_link"/><link name="upper"/><link name="fore"/><link name="tool0"/>
  <link name="camera"/><link name="finger"/>
  <joint name="shoulder" type="revolute"><parent link="base_link"/><child link="upper"/>
    <origin xyz="0 0 0.3" rpy="0 0 0.2"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" velocity="1"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>
    <origin xyz="0.4 0 0" rpy="0.1 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" velocity="1"/></joint>
  <joint name="flange" type="fixed"><parent link="fore"/><child link="tool0"/>
    <origin xyz="0.3 0 0" rpy="0 0.3 0"/></joint>
  <joint name="cam" type="fixed"><parent link="base_link"/><child link="camera"/>
    <origin xyz="0 0.1 0.2"/></joint>
  <joint name="grip" type="prismatic"><parent link="fore"/><child link="finger"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="0.05" velocity="1"/></joint>
</robot>"#;

#[test]
fn a_prefix_that_would_break_the_tf_tree_is_refused_naming_it() {
    assert!(check_prefix("learnt/").is_ok());
    for (p, why) in [
        ("", "nominal frames' names"),
        ("/learnt/", "does not start with '/'"),
        ("my prefix/", "whitespace"),
    ] {
        let e = check_prefix(p).unwrap_err().to_string();
        assert!(e.contains("--tf-prefix") && e.contains(why), "{p:?}: {e}");
    }
}

#[test]
fn an_exact_body_gives_the_frames_its_chain_carries_where_the_description_puts_them() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("arm.urdf");
    std::fs::write(&file, ARM).unwrap();
    let body = Body::urdf(&file, "base_link", "tool0")
        .exact()
        .build()
        .unwrap();
    let mut frames = LearntFrames::new(&body, "base_link", "learnt/").unwrap();
    // The root, the point, then the links the chain carries; not the base, nor the camera
    // fixed to it, nor the finger off the chain.
    assert_eq!(
        frames.frame_ids(),
        [
            "learnt/base_link",
            "learnt/tool0",
            "learnt/upper",
            "learnt/fore"
        ]
    );
    let q = [0.7, -0.4];
    let stamp = Time::new(3, 4);
    let ts = frames.at(&body, &q, stamp).unwrap();
    assert_eq!(ts[0].header.frame_id, "base_link");
    assert_eq!(ts[0].child_frame_id, "learnt/base_link");
    let chain = body.chain();
    let model = chain.model();
    let mut posture = model.home();
    for (&j, &v) in chain.joint_indices().iter().zip(&q) {
        posture[j] = v;
    }
    let mut poses = vec![nalgebra::Isometry3::identity(); model.joints.len()];
    model.forward_joints(&posture, &mut poses);
    for t in &ts[1..] {
        assert_eq!(t.header.frame_id, "learnt/base_link");
        assert_eq!(t.header.stamp, stamp);
        let name = t.child_frame_id.strip_prefix("learnt/").unwrap();
        let want = model.frame_pose(model.frame_index(name).unwrap(), &poses);
        let tr = t.transform.translation;
        let got = nalgebra::Vector3::new(tr.x, tr.y, tr.z);
        assert!((got - want.translation.vector).norm() < 1e-12, "{name}");
        let r = t.transform.rotation;
        let got = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            r.w, r.x, r.y, r.z,
        ));
        assert!(got.angle_to(&want.rotation) < 1e-12, "{name}");
    }
    // The tool moves with the joints.
    let moved = frames.at(&body, &[0.0, 0.0], stamp).unwrap();
    assert!((moved[1].transform.translation.x - ts[1].transform.translation.x).abs() > 0.01);
}

#[test]
fn a_chain_schema_places_its_links_and_an_mlp_its_points_alone() {
    let chain = Body::builtin("icub").shipped().build().unwrap();
    let frames = LearntFrames::new(&chain, "root_link", "s/").unwrap();
    let ids = frames.frame_ids();
    assert_eq!(ids[..2], ["s/root_link", "s/r_palm"]);
    assert!(ids.len() > 2, "{ids:?}");
    let mlp = Body::builtin("icub")
        .chain("right_arm_torso")
        .schema_file(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/schemas/icub-right_arm_torso-sin3.safetensors"
        ))
        .build()
        .unwrap();
    let mut frames = LearntFrames::new(&mlp, "root_link", "s/").unwrap();
    assert_eq!(frames.frame_ids(), ["s/root_link", "s/r_palm"]);
    let q = mlp.random_postures(1, 3).remove(0);
    let ts = frames.at(&mlp, &q, Time::ZERO).unwrap();
    let t = ts[1].transform;
    let x = mlp.fk(&q).unwrap()[0];
    assert_eq!([t.translation.x, t.translation.y, t.translation.z], x);
    assert_eq!(
        [t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w],
        [0.0, 0.0, 0.0, 1.0]
    );
}
