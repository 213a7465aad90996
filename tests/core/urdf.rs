//! URDF import: equivalence with the built-in DH tables, Jacobians, and errors that name the element.

use crate::common;

use bodyschema::kinematics::visual::{Geometry, MeshRoots, Visuals};
use bodyschema::kinematics::{Chain, builtin, urdf};
use common::*;
use nalgebra::{DMatrix, Isometry3};
use std::sync::Arc;

/// The TX90L as the ROS-Industrial URDF describes it (facts/kinematics.md §2.1: joint origins,
/// axes and limits of tx90l_macro.xacro), an independent description from our DH table.
const TX90L_URDF: &str = r#"<?xml version="1.0"?>
<robot name="tx90l">
  <link name="base_link"/> <link name="link_1"/> <link name="link_2"/> <link name="link_3"/>
  <link name="link_4"/> <link name="link_5"/> <link name="link_6"/> <link name="tool0"/>
  <joint name="joint_1" type="revolute"><parent link="base_link"/><child link="link_1"/>
    <origin xyz="0 0 0.478" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="0" velocity="6.98"/></joint>
  <joint name="joint_2" type="revolute"><parent link="link_1"/><child link="link_2"/>
    <origin xyz="0.050 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.268928" upper="2.574360" effort="0" velocity="6.81"/></joint>
  <joint name="joint_3" type="revolute"><parent link="link_2"/><child link="link_3"/>
    <origin xyz="0 0.050 0.500" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.530727" upper="2.530727" effort="0" velocity="7.33"/></joint>
  <joint name="joint_4" type="revolute"><parent link="link_3"/><child link="link_4"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-4.712389" upper="4.712389" effort="0" velocity="9.42"/></joint>
  <joint name="joint_5" type="revolute"><parent link="link_4"/><child link="link_5"/>
    <origin xyz="0 0 0.550" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.007129" upper="2.443461" effort="0" velocity="8.29"/></joint>
  <joint name="joint_6" type="revolute"><parent link="link_5"/><child link="link_6"/>
    <origin xyz="0 0 0.100" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-4.712389" upper="4.712389" effort="0" velocity="13.26"/></joint>
  <joint name="joint_6-tool0" type="fixed"><parent link="link_6"/><child link="tool0"/>
    <origin xyz="0 0 0" rpy="0 0 0"/></joint>
</robot>
"#;

fn urdf_chain(text: &str, base: &str, tips: &[&str]) -> Chain {
    let m = urdf::load_str(text, "test.urdf", base, tips).unwrap();
    Chain::named(Arc::new(m), urdf::CHAIN).unwrap()
}

#[test]
fn tx90l_urdf_equals_the_dh_table() {
    let u = urdf_chain(TX90L_URDF, "base_link", &["tool0"]);
    assert_eq!(u.dof(), 6);
    let d = chain("staubli-tx90l", "arm")
        .with_points(&["flange"])
        .unwrap();
    let (mut wu, mut wd) = (u.workspace(), d.workspace());
    let mut pu = [Isometry3::identity()];
    let mut pd = [Isometry3::identity()];
    let mut rng = rng(1);
    for _ in 0..200 {
        let q = random_posture(&d, &mut rng);
        u.poses(&mut wu, &q, &mut pu).unwrap();
        d.poses(&mut wd, &q, &mut pd).unwrap();
        let dt = (pu[0].translation.vector - pd[0].translation.vector).norm();
        let dr = pu[0].rotation.angle_to(&pd[0].rotation);
        assert!(dt < 1e-12 && dr < 1e-12, "q {q:?}: {dt} m, {dr} rad");
    }
}

#[test]
fn icub_written_as_urdf_gives_the_same_kinematics() {
    let model = builtin::load("icub").unwrap();
    let text = urdf::to_urdf(&model);
    let u = urdf_chain(&text, "root", &["r_palm", "l_palm"]);
    let d = chain("icub", "both_arms_torso")
        .with_points(&["r_palm", "l_palm"])
        .unwrap();
    assert_eq!(
        u.joint_names().collect::<Vec<_>>(),
        d.joint_names().collect::<Vec<_>>()
    );
    assert_eq!(u.limits(), d.limits());
    let mut rng = rng(2);
    for _ in 0..200 {
        let q = random_posture(&d, &mut rng);
        let (xu, xd) = (positions(&u, &q), positions(&d, &q));
        for k in 0..6 {
            assert!((xu[k] - xd[k]).abs() < 1e-12, "{xu:?} vs {xd:?}");
        }
    }
}

/// A small robot with rpy origins, a prismatic and a continuous joint, and a fixed tool.
const MIXED_URDF: &str = r#"<robot name="mixed">
  <link name="world"/><link name="base"/><link name="a"/><link name="b"/><link name="c"/><link name="tip"/>
  <link name="finger"/>
  <joint name="mount" type="fixed"><parent link="world"/><child link="base"/>
    <origin xyz="0.1 0 0.2" rpy="0.3 0 0"/></joint>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="a"/>
    <origin xyz="0 0 0.1" rpy="0 0.2 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="slide" type="prismatic"><parent link="a"/><child link="b"/>
    <origin xyz="0.2 0 0" rpy="0.1 -0.4 0.7"/><axis xyz="1 1 0"/>
    <limit lower="0" upper="0.3" effort="1" velocity="0.5"/></joint>
  <joint name="spin" type="continuous"><parent link="b"/><child link="c"/>
    <origin xyz="0 0.1 0.05" rpy="1.2 0 -0.3"/><axis xyz="0 1 1"/></joint>
  <joint name="tool" type="fixed"><parent link="c"/><child link="tip"/>
    <origin xyz="0.15 0.02 0" rpy="0 0 0"/></joint>
  <joint name="grip" type="prismatic"><parent link="c"/><child link="finger"/>
    <origin xyz="0 0 0"/><axis xyz="1 0 0"/>
    <mimic joint="spin"/><limit lower="0" upper="0.1" effort="1" velocity="1"/></joint>
</robot>"#;

#[test]
fn urdf_jacobian_equals_finite_differences() {
    let c = urdf_chain(MIXED_URDF, "world", &["tip"]);
    assert_eq!(c.dof(), 3);
    let mut rng = rng(4);
    for _ in 0..50 {
        let q = random_posture(&c, &mut rng);
        let mut ws = c.workspace();
        let mut x = vec![0.0; 3];
        let mut j = DMatrix::zeros(3, 3);
        c.jacobian(&mut ws, &q, &mut x, &mut j).unwrap();
        let fd =
            finite_difference_jacobian(|q, x| c.positions(&mut ws, q, x).unwrap(), &q, 3, 1e-6);
        let e = (&j - &fd).norm() / j.norm();
        assert!(e <= 1e-6, "relative error {e}");
    }
}

#[test]
fn fixed_joints_are_folded_and_the_base_can_be_any_link() {
    // From "base" (below the fixed mount) the tip is the same point minus the mount transform.
    let from_world = urdf_chain(MIXED_URDF, "world", &["tip"]);
    let from_base = urdf_chain(MIXED_URDF, "base", &["tip"]);
    let mount = Isometry3::from_parts(
        nalgebra::Translation3::new(0.1, 0.0, 0.2),
        nalgebra::UnitQuaternion::from_euler_angles(0.3, 0.0, 0.0),
    );
    let q = [0.4, 0.1, -1.0];
    let xw = positions(&from_world, &q);
    let xb = positions(&from_base, &q);
    let p = mount * nalgebra::Point3::new(xb[0], xb[1], xb[2]);
    assert!((p.coords - nalgebra::Vector3::new(xw[0], xw[1], xw[2])).norm() < 1e-14);
}

fn load_err(text: &str, base: &str, tips: &[&str]) -> String {
    urdf::load_str(text, "bad.urdf", base, tips)
        .unwrap_err()
        .to_string()
}

const TWO_LINKS: &str = r#"<robot name="r"><link name="l0"/><link name="l1"/>
  <joint name="j" type="revolute"><parent link="l0"/><child link="l1"/>
    <origin xyz="ORIGIN" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#;

#[test]
fn error_missing_link() {
    let t = TWO_LINKS
        .replace("<link name=\"l1\"/>", "")
        .replace("ORIGIN", "0 0 0");
    let e = load_err(&t, "l0", &["l1"]);
    assert!(
        e.contains("bad.urdf") && e.contains("joint 'j'") && e.contains("'l1' is not defined"),
        "{e}"
    );
}

#[test]
fn error_cycle() {
    let t = r#"<robot name="r"><link name="a"/><link name="b"/>
      <joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>
      <joint name="ba" type="fixed"><parent link="b"/><child link="a"/></joint></robot>"#;
    let e = load_err(t, "a", &["b"]);
    assert!(
        e.contains("loop") && (e.contains("'ab'") || e.contains("'ba'")),
        "{e}"
    );
}

#[test]
fn error_link_with_two_parents() {
    let t = r#"<robot name="r"><link name="a"/><link name="b"/><link name="c"/>
      <joint name="ac" type="fixed"><parent link="a"/><child link="c"/></joint>
      <joint name="bc" type="fixed"><parent link="b"/><child link="c"/></joint></robot>"#;
    let e = load_err(t, "a", &["c"]);
    assert!(
        e.contains("'c'") && e.contains("'ac'") && e.contains("'bc'"),
        "{e}"
    );
}

#[test]
fn error_non_numeric_origin() {
    let e = load_err(&TWO_LINKS.replace("ORIGIN", "0 zero 0"), "l0", &["l1"]);
    assert!(
        e.contains("joint 'j'") && e.contains("'zero' is not a number"),
        "{e}"
    );
}

#[test]
fn error_nan_origin() {
    let e = load_err(&TWO_LINKS.replace("ORIGIN", "0 NaN 0"), "l0", &["l1"]);
    assert!(
        e.contains("joint 'j'") && e.contains("'NaN' is not a finite number"),
        "{e}"
    );
}

#[test]
fn error_wrong_number_count_in_origin() {
    let e = load_err(&TWO_LINKS.replace("ORIGIN", "0 0"), "l0", &["l1"]);
    assert!(e.contains("joint 'j'") && e.contains("expected 3"), "{e}");
}

#[test]
fn error_unknown_joint_type() {
    let t = TWO_LINKS
        .replace("ORIGIN", "0 0 0")
        .replace("revolute", "hinge");
    let e = load_err(&t, "l0", &["l1"]);
    assert!(
        e.contains("joint 'j'") && e.contains("unknown type 'hinge'"),
        "{e}"
    );
}

#[test]
fn error_unsupported_joint_type_on_the_chain() {
    let t = TWO_LINKS
        .replace("ORIGIN", "0 0 0")
        .replace("type=\"revolute\"", "type=\"floating\"");
    let e = load_err(&t, "l0", &["l1"]);
    assert!(e.contains("joint 'j'") && e.contains("'floating'"), "{e}");
}

#[test]
fn error_mimic_joint_on_the_chain() {
    let e = load_err(MIXED_URDF, "world", &["finger"]);
    assert!(e.contains("joint 'grip'") && e.contains("mimic"), "{e}");
    // Off the chain, a mimic joint is ignored.
    assert!(urdf::load_str(MIXED_URDF, "ok.urdf", "world", &["tip"]).is_ok());
}

#[test]
fn error_unknown_base_and_tip() {
    let t = TWO_LINKS.replace("ORIGIN", "0 0 0");
    let e = load_err(&t, "pelvis", &["l1"]);
    assert!(
        e.contains("base link 'pelvis'") && e.contains("l0, l1"),
        "{e}"
    );
    let e = load_err(&t, "l0", &["hand"]);
    assert!(e.contains("tip link 'hand'"), "{e}");
    let e = load_err(&t, "l1", &["l0"]);
    assert!(e.contains("'l0' is not below base link 'l1'"), "{e}");
}

#[test]
fn error_revolute_without_limit_and_malformed_xml() {
    let t = TWO_LINKS.replace("ORIGIN", "0 0 0");
    let t2 = t.replace(
        r#"<limit lower="-1" upper="1" effort="1" velocity="1"/>"#,
        "",
    );
    let e = load_err(&t2, "l0", &["l1"]);
    assert!(e.contains("joint 'j'") && e.contains("<limit>"), "{e}");
    let e = load_err(&t[..t.len() - 20], "l0", &["l1"]);
    assert!(e.contains("bad.urdf") && e.contains("XML"), "{e}");
}

#[test]
fn error_missing_file_names_the_path() {
    let e = urdf::load_file(std::path::Path::new("/nonexistent/robot.urdf"), "a", &["b"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/robot.urdf"), "{e}");
}

#[test]
fn a_long_chain_loads_in_time_linear_in_its_joints() {
    let chain_of = |n: usize| {
        let mut s = String::from("<robot name=\"r\"><link name=\"l0\"/>");
        for i in 1..=n {
            s.push_str(&format!(
                "<link name=\"l{i}\"/><joint name=\"j{i}\" type=\"revolute\"><parent link=\"l{}\"/>\
                 <child link=\"l{i}\"/><origin xyz=\"0 0 0.001\" rpy=\"0 0 0\"/><axis xyz=\"0 0 1\"/>\
                 <limit lower=\"-1\" upper=\"1\" velocity=\"1\" effort=\"1\"/></joint>",
                i - 1
            ));
        }
        s + "</robot>"
    };
    let time = |n: usize| {
        let text = chain_of(n);
        let t = std::time::Instant::now();
        let model = urdf::load_str(&text, "chain.urdf", "l0", &[&format!("l{n}")]).unwrap();
        let chain = Chain::named(Arc::new(model), urdf::CHAIN).unwrap();
        assert_eq!(chain.dof(), n);
        t.elapsed().as_secs_f64()
    };
    time(500);
    // Ten times the joints: about ten times the time (it was over a hundred).
    let (small, large) = (time(1_000), time(10_000));
    assert!(
        large < 30.0 * small,
        "1,000 joints {small:.3} s, 10,000 {large:.3} s"
    );
}

/// A two-link arm with visuals: a box coloured by a robot-level material, a sphere with its own
/// colour beside a `<texture/>` without a file (as example-robot-data's iCub has), and
/// elements the reader passes over (inertia, collision, Gazebo).
const WITH_VISUALS: &str = r#"<?xml version="1.0"?>
<robot name="arm">
  <material name="blue"><color rgba="0 0 0.8 1"/></material>
  <link name="base_link">
    <inertial><mass value="not read"/></inertial>
    <visual><origin xyz="0 0 0.05"/><geometry><box size="0.1 0.2 0.1"/></geometry>
      <material name="blue"/></visual>
    <collision><geometry><mesh filename=""/></geometry></collision>
  </link>
  <link name="tool">
    <visual><geometry><sphere radius="0.02"/></geometry>
      <material name="skin"><color rgba="1 0.5 0 1"/><texture/></material></visual>
  </link>
  <joint name="j" type="revolute"><parent link="base_link"/><child link="tool"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" velocity="2"/></joint>
  <gazebo reference="tool"><joint name="not a joint"/></gazebo>
</robot>"#;

fn with_visuals(text: &str) -> bodyschema::Result<(bodyschema::kinematics::Model, Visuals)> {
    let dir = tempfile::tempdir().unwrap();
    let roots = MeshRoots::of_folder(dir.path()).unwrap();
    urdf::load_str_with_visuals(text, "arm.urdf", &roots, "base_link", &["tool"])
}

#[test]
fn visuals_take_their_own_colour_or_the_robot_level_material_it_names() {
    let (model, visuals) = with_visuals(WITH_VISUALS).unwrap();
    assert_eq!(model.joints.len(), 1);
    assert_eq!(model.joints[0].velocity_limit, Some(2.0));
    let [b, s] = &visuals.elements[..] else {
        panic!("{visuals:?}")
    };
    assert_eq!((b.link.as_str(), b.parent), ("base_link", None));
    assert_eq!(
        b.geometry,
        Geometry::Box {
            size: [0.1, 0.2, 0.1]
        }
    );
    assert_eq!(b.rgba, Some([0.0, 0.0, 0.8, 1.0]));
    assert!((b.origin.translation.vector.z - 0.05).abs() < 1e-15);
    assert_eq!((s.link.as_str(), s.parent), ("tool", Some(0)));
    assert_eq!(s.geometry, Geometry::Sphere { radius: 0.02 });
    assert_eq!(s.rgba, Some([1.0, 0.5, 0.0, 1.0]));
    assert!(visuals.skipped.is_empty());
}

#[test]
fn error_visual_without_a_shape_and_a_root_that_is_not_a_robot() {
    let t = WITH_VISUALS.replace(r#"<sphere radius="0.02"/>"#, "<plane/>");
    let e = with_visuals(&t).unwrap_err().to_string();
    assert!(
        e.contains("arm.urdf") && e.contains("link 'tool': <visual> 1 has no geometry"),
        "{e}"
    );
    // Without visuals the same file loads: nothing of the visual is read.
    assert!(urdf::load_str(&t, "arm.urdf", "base_link", &["tool"]).is_ok());
    let t = WITH_VISUALS.replace(r#"<box size="0.1 0.2 0.1"/>"#, r#"<box size="0.1 0 0.1"/>"#);
    let e = with_visuals(&t).unwrap_err().to_string();
    assert!(
        e.contains("link 'base_link': <visual> 1: <box size=\"0.1 0 0.1\">: '0' is not above zero"),
        "{e}"
    );
    let t = WITH_VISUALS
        .replace("<robot name=\"arm\">", "<sdf>")
        .replace("</robot>", "</sdf>");
    let e = load_err(&t, "base_link", &["tool"]);
    assert!(e.contains("the root element is <sdf>, not <robot>"), "{e}");
    let t = WITH_VISUALS.replace(r#"<parent link="base_link"/>"#, "");
    let e = load_err(&t, "base_link", &["tool"]);
    assert!(e.contains("joint 'j' has no <parent link="), "{e}");
}

/// example-robot-data's robots folder: `$BODYSCHEMA_URDF_CORPUS`, else the one its PyPI wheel
/// installs into target/test-venv (scripts/test-venv.sh).
fn urdf_corpus() -> Option<std::path::PathBuf> {
    if let Some(d) = std::env::var_os("BODYSCHEMA_URDF_CORPUS") {
        return Some(d.into());
    }
    let lib = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/test-venv/lib");
    std::fs::read_dir(lib).ok()?.flatten().find_map(|py| {
        let d = py
            .path()
            .join("site-packages/cmeel.prefix/share/example-robot-data/robots");
        d.is_dir().then_some(d)
    })
}

fn urdf_files(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir).unwrap().flatten().collect();
    entries.sort_by_key(|e| e.path());
    for e in entries {
        let p = e.path();
        if p.is_dir() {
            urdf_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "urdf") {
            out.push(p);
        }
    }
}

/// What urdfdom accepts but a chain of bodyschema's cannot be: a reason a chain to one leaf may
/// fail for, never the URDF as a whole.
const CHAIN_LIMITS: [&str; 3] = [
    "mimic joints are not supported",
    "which bodyschema does not support",
    "no moving joint between base",
];

#[test]
fn every_urdf_of_example_robot_data_loads() {
    let Some(dir) = urdf_corpus() else {
        assert!(
            std::env::var_os("BODYSCHEMA_NEED_URDF_CORPUS").is_none(),
            "BODYSCHEMA_NEED_URDF_CORPUS is set but there is no corpus: run scripts/test-venv.sh \
             or set BODYSCHEMA_URDF_CORPUS to example-robot-data's robots folder"
        );
        eprintln!(
            "SKIPPED: no URDF corpus (scripts/test-venv.sh installs example-robot-data into \
             target/test-venv; or set BODYSCHEMA_URDF_CORPUS to its robots folder)"
        );
        return;
    };
    let mut files = Vec::new();
    urdf_files(&dir, &mut files);
    assert!(
        files.len() >= 60,
        "{} URDFs in {}",
        files.len(),
        dir.display()
    );
    let (mut chains, mut chains_ok, mut meshes, mut drawn) = (0, 0, 0, 0);
    let mut limits = std::collections::BTreeMap::<&str, usize>::new();
    let mut lines = Vec::new();
    let mut unread = std::collections::BTreeMap::<String, usize>::new();
    let mut refused = Vec::new();
    for f in &files {
        let name = f.strip_prefix(&dir).unwrap().display().to_string();
        let text = std::fs::read_to_string(f).unwrap();
        // It must parse, as one tree, unless urdfdom refuses it too: urdfdom's parseURDF
        // wants a robot with a name and a link ("No link elements found in urdf file").
        let (root, leaves) = match urdf::root_and_leaves(&text, &name) {
            Ok(r) => r,
            Err(e) if e.to_string().contains("no link: a URDF needs at least one") => {
                assert!(!text.contains("<link"), "{name}: {e}");
                refused.push(format!("{name}: {e}"));
                continue;
            }
            Err(e) => panic!("{name} does not load: {e}"),
        };
        let roots = MeshRoots::of_urdf(f).unwrap();
        let mut ok = 0;
        let mut why = Vec::new();
        for leaf in &leaves {
            chains += 1;
            match urdf::load_str_with_visuals(&text, &name, &roots, &root, &[leaf.as_str()]) {
                Ok((model, visuals)) => {
                    ok += 1;
                    assert!(!model.joints.is_empty(), "{name}: {root} → {leaf}");
                    meshes += visuals.skipped.len()
                        + visuals
                            .elements
                            .iter()
                            .filter(|v| matches!(v.geometry, Geometry::Mesh { .. }))
                            .count();
                    drawn += visuals
                        .elements
                        .iter()
                        .filter(|v| matches!(v.geometry, Geometry::Mesh { .. }))
                        .count();
                    // Every package:// mesh is found (the corpus ships its meshes); only
                    // formats the view does not draw (Ogre's .mesh) are left.
                    for s in &visuals.skipped {
                        let ext = s.what.rsplit('.').next().unwrap_or("").to_lowercase();
                        *unread.entry(ext).or_default() += 1;
                        assert!(
                            s.reason.contains("not a format the view draws"),
                            "{name}: link {}: {} ({})",
                            s.link,
                            s.what,
                            s.reason
                        );
                    }
                }
                Err(e) => {
                    let e = e.to_string();
                    let limit = CHAIN_LIMITS
                        .iter()
                        .find(|l| e.contains(*l))
                        .unwrap_or_else(|| panic!("{name}: {root} → {leaf}: {e}"));
                    *limits.entry(limit).or_default() += 1;
                    why.push(format!("{leaf}: {e}"));
                }
            }
        }
        chains_ok += ok;
        // Each robot with a moving joint gives at least one chain; what fails is a chain
        // through a mimic joint, a floating or planar joint, or to a link with no moving joint
        // above it (a robot of one link, or of fixed joints only, has no chain at all).
        let rigid = why.iter().all(|w| w.contains("no moving joint"));
        assert!(
            ok > 0 || rigid,
            "{name}: no chain from {root} loads: {why:?}"
        );
        let mimic = why.iter().filter(|w| w.contains("mimic")).count();
        lines.push(format!(
            "{name}: {ok} of {} chains from {root} ({mimic} through a mimic joint, {} to a link \
             fixed to the root)",
            leaves.len(),
            why.len() - mimic
        ));
    }
    eprintln!(
        "{} URDFs of {} load; {chains_ok} of {chains} chains root → leaf load, the others at \
         {limits:?}; {drawn} of {meshes} visual meshes are read (the others, by format: {unread:?})\n{}\n\
         refused, as urdfdom refuses them:\n{}",
        files.len() - refused.len(),
        files.len(),
        lines.join("\n"),
        refused.join("\n")
    );
}

#[test]
fn package_meshes_resolve_through_ament_prefix_path_and_name_a_missing_package() {
    let prefix = tempfile::tempdir().unwrap();
    let share = prefix.path().join("share/arm_description/meshes");
    std::fs::create_dir_all(&share).unwrap();
    std::fs::write(share.join("base.stl"), "solid base\nendsolid base\n").unwrap();
    let text = WITH_VISUALS.replace(
        "<box size=\"0.1 0.2 0.1\"/>",
        "<mesh filename=\"package://arm_description/meshes/base.stl\"/>",
    );
    let elsewhere = tempfile::tempdir().unwrap();
    let load = |roots: &MeshRoots| {
        urdf::load_str_with_visuals(&text, "arm.urdf", roots, "base_link", &["tool"]).unwrap()
    };
    let bare = MeshRoots::of_folder(elsewhere.path()).unwrap();
    let (_, v) = load(
        &bare
            .clone()
            .with_ros_paths(None, Some(prefix.path().as_os_str())),
    );
    assert!(v.skipped.is_empty(), "{:?}", v.skipped);
    assert!(
        matches!(&v.elements[0].geometry, Geometry::Mesh { .. }),
        "{:?}",
        v.elements[0]
    );
    // The same through ROS_PACKAGE_PATH, which names the folders holding packages.
    let (_, v) = load(
        &bare
            .clone()
            .with_ros_paths(Some(prefix.path().join("share").as_os_str()), None),
    );
    assert!(v.skipped.is_empty(), "{:?}", v.skipped);
    // Without either, the mesh is skipped and the reason names the package and the variables.
    let (_, v) = load(&bare);
    let s = &v.skipped[0];
    assert!(
        s.reason.contains("package 'arm_description' not found")
            && s.reason.contains("ROS_PACKAGE_PATH"),
        "{}",
        s.reason
    );
}

#[test]
fn gazebo_unlimited_joints_turn_freely_and_a_boundless_slide_is_refused() {
    let t = TWO_LINKS
        .replace("ORIGIN", "0 0 0")
        .replace("lower=\"-1\" upper=\"1\"", "lower=\"-1e16\" upper=\"1e16\"")
        .replace("velocity=\"1\"", "velocity=\"1e16\"");
    let m = urdf::load_str(&t, "r.urdf", "l0", &["l1"]).unwrap();
    let j = &m.joints[0];
    assert_eq!(j.kind, bodyschema::kinematics::JointKind::Continuous);
    assert!(j.limits.is_none() && j.velocity_limit.is_none());
    let e = load_err(&t.replace("revolute", "prismatic"), "l0", &["l1"]);
    assert!(
        e.contains("joint 'j'") && e.contains("lower=-10000000000000000"),
        "{e}"
    );
}

/// The TX90L written as xacro writes its output: an XML declaration and a generated-file banner,
/// xacro's namespace on `<robot>`, numbers as Python prints them (exponents, signs, `0.0`) with
/// stray whitespace and line breaks, empty origins, `<dynamics>` and `<safety_controller>`, and
/// `<transmission>`, `<ros2_control>` and `<gazebo>` blocks whose own `<joint>` elements name
/// the robot's joints (urdfdom reads only `<robot>`'s direct children as joints).
fn as_xacro_writes_it(urdf: &str) -> String {
    let body = urdf
        .trim_start_matches("<?xml version=\"1.0\"?>\n")
        .replace(
            "<robot name=\"tx90l\">",
            "<robot name=\"tx90l\" xmlns:xacro=\"http://www.ros.org/wiki/xacro\">",
        )
        .replace("xyz=\"0 0 0.478\"", "xyz=\"0.0 0.0 4.78e-1 \"")
        .replace("xyz=\"0.050 0 0\"", "xyz=\"\n        5.0E-02\t0 -0.0\"")
        .replace("xyz=\"0 0.050 0.500\"", "xyz=\"+0 0.05 0.5000000000000000\"")
        .replace("rpy=\"0 0 0\"", "rpy=\"0.0  0.0 0.0\"")
        .replace(
            "<origin xyz=\"0 0 0\" rpy=\"0.0  0.0 0.0\"/></joint>\n</robot>",
            "<origin/></joint>\n</robot>",
        )
        .replace(
            "effort=\"0\" velocity=\"6.98\"/>",
            "effort=\"0\" velocity=\"6.98\"/>\n    <dynamics damping=\"0.0\" friction=\"0.0\"/>\n    \
             <safety_controller k_position=\"100\" k_velocity=\"40\" soft_lower_limit=\"-3\" \
             soft_upper_limit=\"3\"/>",
        );
    let extras = r#"
  <transmission name="joint_1_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint_1"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="joint_1_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <ros2_control name="tx90l" type="system">
    <hardware><plugin>mock_components/GenericSystem</plugin><param name="calculate_dynamics">false</param></hardware>
    <joint name="joint_2"><command_interface name="position"><param name="min">-2</param></command_interface>
      <state_interface name="position"><param name="initial_value">0.0</param></state_interface></joint>
  </ros2_control>
  <gazebo><plugin filename="libgazebo_ros2_control.so" name="gazebo_ros2_control"><parameters>x.yaml</parameters></plugin></gazebo>
  <gazebo reference="link_1"><material>Gazebo/Orange</material><selfCollide>true</selfCollide></gazebo>
</robot>"#;
    format!(
        "<?xml version=\"1.0\" ?>\n<!-- =================================================== -->\n\
         <!-- |    This document was autogenerated by xacro from tx90l.urdf.xacro  | -->\n\
         <!-- |    EDITING THIS FILE BY HAND IS NOT RECOMMENDED                    | -->\n\
         <!-- =================================================== -->\n{}",
        body.replace("\n</robot>", extras)
    )
}

#[test]
fn xacro_output_loads_as_the_same_robot() {
    let quirky = as_xacro_writes_it(TX90L_URDF);
    for changed in [
        "4.78e-1",
        "5.0E-02\t0 -0.0",
        "+0 0.05",
        "<origin/>",
        "<transmission",
        "<ros2_control",
        "xmlns:xacro",
    ] {
        assert!(quirky.contains(changed), "{changed} missing from\n{quirky}");
    }
    let (plain, xacro) = (
        urdf_chain(TX90L_URDF, "base_link", &["tool0"]),
        urdf_chain(&quirky, "base_link", &["tool0"]),
    );
    assert_eq!(
        plain.joint_names().collect::<Vec<_>>(),
        xacro.joint_names().collect::<Vec<_>>()
    );
    assert_eq!(
        format!("{:?}", plain.limits()),
        format!("{:?}", xacro.limits())
    );
    let (mut wp, mut wx) = (plain.workspace(), xacro.workspace());
    let (mut pp, mut px) = ([Isometry3::identity()], [Isometry3::identity()]);
    let mut rng = rng(7);
    for _ in 0..100 {
        let q = random_posture(&plain, &mut rng);
        plain.poses(&mut wp, &q, &mut pp).unwrap();
        xacro.poses(&mut wx, &q, &mut px).unwrap();
        assert_eq!(pp[0], px[0], "q {q:?}");
    }
}
