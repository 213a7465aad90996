//! A URDF robot drawn by its `<visual>` meshes and primitives: the visuals sit on the right
//! joints with the folded fixed joints composed in, bad geometry is refused by name, meshes
//! that cannot be drawn are skipped with the reason, and in Chromium the meshes' pixels are
//! where the projection of their vertices says, and move when the page plays.

use std::f64::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};
use std::time::Duration;

use bodyschema::io::trajectory::TrajectoryFile;
use bodyschema::kinematics::visual::{Geometry, MeshFormat, MeshRoots, Visuals};
use bodyschema::kinematics::{Model, urdf};
use bodyschema::view::{MESH_BYTES_LIMIT, RobotId, View, link_segments};
use nalgebra::{Isometry3, Matrix3, Point3};
use serde_json::json;

use super::cdp::Browser;
use super::{
    BG, H, W, assert_background_away, assert_drawn_at, bodyschema, far, keep, on_canvas, project,
};

type Tri = [[f64; 3]; 3];

/// The unit cube's 12 triangles, centred on the origin.
fn cube() -> Vec<Tri> {
    let c = |i: usize| {
        [
            if i & 1 == 0 { -0.5 } else { 0.5 },
            if i & 2 == 0 { -0.5 } else { 0.5 },
            if i & 4 == 0 { -0.5 } else { 0.5 },
        ]
    };
    let quads = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    quads
        .iter()
        .flat_map(|q| [[c(q[0]), c(q[1]), c(q[2])], [c(q[0]), c(q[2]), c(q[3])]])
        .collect()
}

/// A wedge (a triangular prism), 0.08 x 0.06 x 0.04 m, as ASCII OBJ and its triangles.
fn wedge() -> (String, Vec<Tri>) {
    let v = [
        [0.0, 0.0, 0.0],
        [0.08, 0.0, 0.0],
        [0.0, 0.06, 0.0],
        [0.0, 0.0, 0.04],
        [0.08, 0.0, 0.04],
        [0.0, 0.06, 0.04],
    ];
    let faces = [
        [0, 2, 1],
        [3, 4, 5],
        [0, 1, 4],
        [0, 4, 3],
        [1, 2, 5],
        [1, 5, 4],
        [2, 0, 3],
        [2, 3, 5],
    ];
    let mut obj = String::from("# a wedge\no wedge\n");
    for p in &v {
        obj += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    for f in &faces {
        obj += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    (obj, faces.iter().map(|f| f.map(|i| v[i])).collect())
}

fn binary_stl(tris: &[Tri]) -> Vec<u8> {
    let mut b = vec![0u8; 80];
    b.extend((tris.len() as u32).to_le_bytes());
    for t in tris {
        b.extend([0f32; 3].iter().flat_map(|x| x.to_le_bytes()));
        for p in t {
            b.extend(p.iter().flat_map(|x| (*x as f32).to_le_bytes()));
        }
        b.extend([0, 0]);
    }
    b
}

/// A blue block 12 x 8 x 5 cm in COLLADA, in centimetres with z up, and its triangles (m).
fn block() -> (String, Vec<Tri>) {
    let tris: Vec<Tri> = cube()
        .iter()
        .map(|t| t.map(|p| [p[0] * 12.0, p[1] * 8.0, p[2] * 5.0]))
        .collect();
    let positions: Vec<String> = tris
        .iter()
        .flatten()
        .flatten()
        .map(|x| x.to_string())
        .collect();
    let n = tris.len();
    let p: Vec<String> = (0..3 * n).map(|i| i.to_string()).collect();
    let dae = format!(
        r##"<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="centimeter" meter="0.01"/><up_axis>Z_UP</up_axis></asset>
  <library_effects><effect id="blue-fx"><profile_COMMON><technique sid="common"><phong>
    <diffuse><color>0 0 1 1</color></diffuse></phong></technique></profile_COMMON></effect></library_effects>
  <library_materials><material id="blue" name="blue"><instance_effect url="#blue-fx"/></material></library_materials>
  <library_geometries>
    <geometry id="block" name="block"><mesh>
      <source id="block-pos">
        <float_array id="block-pos-array" count="{}">{}</float_array>
        <technique_common><accessor source="#block-pos-array" count="{}" stride="3">
          <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
        </accessor></technique_common>
      </source>
      <vertices id="block-vtx"><input semantic="POSITION" source="#block-pos"/></vertices>
      <triangles count="{n}" material="blueSG"><input semantic="VERTEX" source="#block-vtx" offset="0"/><p>{}</p></triangles>
    </mesh></geometry>
  </library_geometries>
  <library_visual_scenes>
    <visual_scene id="scene"><node id="block-node" name="block"><instance_geometry url="#block"><bind_material><technique_common>
      <instance_material symbol="blueSG" target="#blue"/></technique_common></bind_material></instance_geometry></node></visual_scene>
  </library_visual_scenes>
  <scene><instance_visual_scene url="#scene"/></scene>
</COLLADA>
"##,
        positions.len(),
        positions.join(" "),
        3 * n,
        p.join(" ")
    );
    let m: Vec<Tri> = tris
        .iter()
        .map(|t| t.map(|p| p.map(|x| x * 0.01)))
        .collect();
    (dae, m)
}

const LIMIT: &str = r#"<limit lower="-2.5" upper="2.5" effort="1" velocity="2"/>"#;

/// A three-joint arm with a box on its base, an STL (by `package://`) on link 1, a cylinder and
/// (through a fixed joint off the chain) an OBJ wedge on link 2, a missing STL, a COLLADA block
/// (by `file://`) and a sphere on link 3, and the STL again (by a relative path) on the tool.
fn arm_urdf(dae: &Path) -> String {
    format!(
        r#"<?xml version="1.0"?>
<robot name="meshed_arm">
  <material name="steel"><color rgba="0.55 0.6 0.7 1"/></material>
  <link name="base_link">
    <visual><origin xyz="0 0 0.025"/><geometry><box size="0.2 0.16 0.05"/></geometry>
      <material name="steel"/></visual>
  </link>
  <link name="link1">
    <visual><origin xyz="0 0 0.15"/>
      <geometry><mesh filename="package://demo_description/meshes/cube.stl" scale="0.06 0.06 0.3"/></geometry>
      <material name="red"><color rgba="0.8 0.15 0.1 1"/></material></visual>
  </link>
  <link name="link2">
    <visual><origin xyz="0.15 0 0" rpy="0 {h} 0"/><geometry><cylinder radius="0.025" length="0.3"/></geometry></visual>
  </link>
  <link name="link2_cover">
    <visual><origin xyz="0.05 0 0" rpy="0 {h} 0"/><geometry><mesh filename="../meshes/wedge.obj"/></geometry></visual>
  </link>
  <link name="link3">
    <visual><geometry><mesh filename="package://demo_description/meshes/missing.stl"/></geometry></visual>
    <visual><origin xyz="0.05 0 0"/><geometry><mesh filename="file://{dae}"/></geometry></visual>
    <visual><origin xyz="0.1 0 0"/><geometry><sphere radius="0.025"/></geometry></visual>
  </link>
  <link name="tool">
    <visual><geometry><mesh filename="../meshes/cube.stl" scale="0.04 0.04 0.04"/></geometry></visual>
  </link>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.05"/><axis xyz="0 0 1"/>{LIMIT}</joint>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>{LIMIT}</joint>
  <joint name="cover" type="fixed"><parent link="link2"/><child link="link2_cover"/>
    <origin xyz="0.1 0 0" rpy="0 0 {h}"/></joint>
  <joint name="j3" type="revolute"><parent link="link2"/><child link="link3"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>{LIMIT}</joint>
  <joint name="tool_joint" type="fixed"><parent link="link3"/><child link="tool"/>
    <origin xyz="0.12 0 0"/></joint>
</robot>
"#,
        h = FRAC_PI_2,
        dae = dae.display()
    )
}

/// The arm and its meshes in a ROS-like tree under a temporary folder.
struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
    urdf: PathBuf,
    text: String,
    wedge: Vec<Tri>,
    block: Vec<Tri>,
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let root = std::fs::canonicalize(dir.path()).unwrap();
    let pkg = root.join("ws/src/demo_description");
    std::fs::create_dir_all(pkg.join("urdf")).unwrap();
    std::fs::create_dir_all(pkg.join("meshes")).unwrap();
    std::fs::write(pkg.join("meshes/cube.stl"), binary_stl(&cube())).unwrap();
    let (obj, wedge) = wedge();
    std::fs::write(pkg.join("meshes/wedge.obj"), obj).unwrap();
    let (dae, block) = block();
    let dae_path = pkg.join("meshes/block.dae");
    std::fs::write(&dae_path, dae).unwrap();
    let text = arm_urdf(&dae_path);
    let urdf = pkg.join("urdf/arm.urdf");
    std::fs::write(&urdf, &text).unwrap();
    Fixture {
        _dir: dir,
        root,
        urdf,
        text,
        wedge,
        block,
    }
}

fn load(f: &Fixture) -> (Model, Visuals) {
    urdf::load_file_with_visuals(&f.urdf, "base_link", &["tool"]).unwrap()
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

fn visual<'a>(v: &'a Visuals, link: &str, k: usize) -> &'a bodyschema::kinematics::visual::Visual {
    v.elements
        .iter()
        .filter(|e| e.link == link)
        .nth(k)
        .unwrap_or_else(|| panic!("no visual {k} of {link}"))
}

#[test]
fn visuals_sit_on_their_joints_with_the_fixed_joints_composed() {
    let f = fixture();
    let (model, vis) = load(&f);
    let j = |n: &str| Some(model.joint_index(n).unwrap());
    let t = |e: &bodyschema::kinematics::visual::Visual| {
        let v = e.origin.translation.vector;
        [v.x, v.y, v.z]
    };

    let b = visual(&vis, "base_link", 0);
    assert_eq!(b.parent, None);
    assert!(close(&t(b), &[0.0, 0.0, 0.025], 1e-15));
    assert_eq!(
        b.geometry,
        Geometry::Box {
            size: [0.2, 0.16, 0.05]
        }
    );
    assert_eq!(
        b.rgba,
        Some([0.55, 0.6, 0.7, 1.0]),
        "the robot's material by name"
    );

    let c = visual(&vis, "link1", 0);
    assert_eq!(c.parent, j("j1"));
    assert!(close(&t(c), &[0.0, 0.0, 0.15], 1e-15));
    let pkg = f.root.join("ws/src/demo_description");
    match &c.geometry {
        Geometry::Mesh {
            file,
            format,
            scale,
            uri,
        } => {
            assert_eq!(
                file.path(),
                pkg.join("meshes/cube.stl"),
                "package:// found above the URDF"
            );
            assert_eq!(uri, "package://demo_description/meshes/cube.stl");
            assert_eq!((*format, *scale), (MeshFormat::Stl, [0.06, 0.06, 0.3]));
        }
        g => panic!("{g:?}"),
    }
    assert_eq!(c.rgba, Some([0.8, 0.15, 0.1, 1.0]));

    // The cover hangs from link 2 by a fixed joint (0.1 0 0, yaw 90°) off the chain; its visual
    // (0.05 0 0, pitch 90°) lands on j2 with both composed: Rz(90°) Ry(90°).
    let w = visual(&vis, "link2_cover", 0);
    assert_eq!(w.parent, j("j2"));
    assert!(close(&t(w), &[0.1, 0.05, 0.0], 1e-15), "{:?}", t(w));
    let r: Matrix3<f64> = w.origin.rotation.to_rotation_matrix().into_inner();
    let want = Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, 1.0, -1.0, 0.0, 0.0);
    assert!((r - want).abs().max() < 1e-15, "{r}");
    assert!(
        matches!(&w.geometry, Geometry::Mesh { format: MeshFormat::Obj, file, .. } if file.path() == pkg.join("meshes/wedge.obj"))
    );
    assert_eq!(w.rgba, None);

    assert!(matches!(
        visual(&vis, "link2", 0).geometry,
        Geometry::Cylinder {
            radius: 0.025,
            length: 0.3
        }
    ));
    let d = visual(&vis, "link3", 0);
    assert_eq!(d.parent, j("j3"));
    assert!(
        matches!(&d.geometry, Geometry::Mesh { format: MeshFormat::Dae, file, .. } if file.path() == pkg.join("meshes/block.dae"))
    );
    assert_eq!(visual(&vis, "link3", 1).parent, j("j3"));
    // The tool is on the chain behind a fixed joint: its visual sits on j3, 0.12 m out.
    let tool = visual(&vis, "tool", 0);
    assert_eq!(tool.parent, j("j3"));
    assert!(close(&t(tool), &[0.12, 0.0, 0.0], 1e-15));
    assert_eq!(vis.elements.len(), 7);

    // The missing mesh is named with the path looked at.
    assert_eq!(vis.skipped.len(), 1, "{:?}", vis.skipped);
    let s = &vis.skipped[0];
    assert_eq!((s.link.as_str(), s.parent), ("link3", j("j3")));
    assert_eq!(s.what, "package://demo_description/meshes/missing.stl");
    let missing = pkg.join("meshes/missing.stl");
    assert!(
        s.reason
            .contains(&format!("{}: no such file", missing.display())),
        "{}",
        s.reason
    );

    // The kinematics are the same with or without the visuals.
    let plain = urdf::load_file(&f.urdf, "base_link", &["tool"]).unwrap();
    assert_eq!(plain.joints.len(), model.joints.len());
    for (a, b) in plain.joints.iter().zip(&model.joints) {
        assert_eq!((&a.name, a.parent, a.origin), (&b.name, b.parent, b.origin));
    }
    let names = |m: &Model| m.frames.iter().map(|f| f.name.clone()).collect::<Vec<_>>();
    assert_eq!(names(&plain), names(&model));
}

#[test]
fn bad_visual_geometry_is_refused_naming_the_link_and_attribute() {
    let f = fixture();
    let roots = MeshRoots::of_urdf(&f.urdf).unwrap();
    let cases = [
        (
            r#"<box size="0.2 0.16 0.05"/>"#,
            r#"<box size="0.2 -0.16 0.05"/>"#,
            r#"link 'base_link': <visual> 1: <box size="0.2 -0.16 0.05">: '-0.16' is not above zero"#,
        ),
        (
            r#"<sphere radius="0.025"/>"#,
            r#"<sphere radius="nan"/>"#,
            "link 'link3': <visual> 3: <sphere radius=\"nan\">: 'nan' is not a finite number",
        ),
        (
            r#"scale="0.06 0.06 0.3""#,
            r#"scale="0.06 0.06""#,
            "link 'link1': <visual> 1: <mesh scale=\"0.06 0.06\">: expected 3 number(s), found 2",
        ),
        (
            r#"scale="0.04 0.04 0.04""#,
            r#"scale="0.04 0 0.04""#,
            "link 'tool': <visual> 1: <mesh scale=\"0.04 0 0.04\">: '0' is zero",
        ),
        (
            r#"rgba="0.8 0.15 0.1 1""#,
            r#"rgba="0.8 0.15 0.1 2""#,
            "link 'link1': <visual> 1: <color rgba=\"0.8 0.15 0.1 2\">: '2' is not in [0, 1]",
        ),
        (
            r#"rgba="0.55 0.6 0.7 1""#,
            r#"rgba="1.5 0.6 0.7 1""#,
            "material 'steel': <color rgba=\"1.5 0.6 0.7 1\">: '1.5' is not in [0, 1]",
        ),
        (
            r#"<cylinder radius="0.025" length="0.3"/>"#,
            r#"<cylinder radius="0.025"/>"#,
            "link 'link2': <visual> 1: <cylinder> has no length attribute",
        ),
        (
            r#"<origin xyz="0.05 0 0"/><geometry><mesh filename="file"#,
            r#"<origin xyz="0.05 0 1e9"/><geometry><mesh filename="file"#,
            "link 'link3': <visual> 2: <origin xyz=\"0.05 0 1e9\">: '1e9' is beyond",
        ),
    ];
    for (from, to, want) in cases {
        assert!(f.text.contains(from), "{from}");
        let text = f.text.replacen(from, to, 1);
        let e = urdf::load_str_with_visuals(&text, "arm.urdf", &roots, "base_link", &["tool"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("arm.urdf") && e.contains(want), "{to}: {e}");
    }
    // The kinematics alone do not read the visuals.
    let text = f.text.replacen(cases[0].0, cases[0].1, 1);
    urdf::load_str(&text, "arm.urdf", "base_link", &["tool"]).unwrap();
}

#[test]
fn meshes_that_cannot_be_drawn_are_skipped_with_the_reason() {
    let f = fixture();
    let roots = MeshRoots::of_urdf(&f.urdf).unwrap();
    let pkg = f.urdf.parent().unwrap().parent().unwrap();
    std::fs::copy(pkg.join("meshes/cube.stl"), pkg.join("meshes/LOUD.STL")).unwrap();
    std::fs::write(pkg.join("meshes/part.3ds"), b"3ds").unwrap();
    let with = |filename: &str| {
        let text = f
            .text
            .replacen("package://demo_description/meshes/missing.stl", filename, 1);
        urdf::load_str_with_visuals(&text, "arm.urdf", &roots, "base_link", &["tool"])
            .unwrap()
            .1
    };
    for (filename, why) in [
        (
            "../meshes/part.3ds",
            "part.3ds: not a format the view draws (STL, OBJ, DAE)",
        ),
        ("package://nowhere/x.stl", "package 'nowhere' not found"),
        ("http://example.com/x.stl", "'http://' is not a file"),
        ("package://demo_description", "is not package://NAME/PATH"),
    ] {
        let v = with(filename);
        assert_eq!(v.skipped.len(), 1, "{filename}");
        assert!(
            v.skipped[0].reason.contains(why),
            "{filename}: {}",
            v.skipped[0].reason
        );
        assert_eq!(v.skipped[0].what, filename);
    }
    // Extensions in any case.
    let v = with("package://demo_description/meshes/LOUD.STL");
    assert!(v.skipped.is_empty(), "{:?}", v.skipped);
    // Another package of the workspace is read only when a mesh root holds it (ROS_PACKAGE_PATH
    // or --mesh-root): it lies outside this URDF's own package.
    let elsewhere = f.root.join("ws/src/other_description/urdf");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let text = f
        .text
        .replace("../meshes/", "package://demo_description/meshes/");
    let own = MeshRoots::of_folder(&elsewhere).unwrap();
    let (_, v) =
        urdf::load_str_with_visuals(&text, "arm.urdf", &own, "base_link", &["tool"]).unwrap();
    let s = v.skipped.iter().find(|s| s.link == "link2_cover").unwrap();
    assert!(
        s.reason.contains("package 'demo_description' not found"),
        "{}",
        s.reason
    );
    let ws = own.with_root(&f.root.join("ws/src")).unwrap();
    let (_, v) =
        urdf::load_str_with_visuals(&text, "arm.urdf", &ws, "base_link", &["tool"]).unwrap();
    let wedge = v.elements.iter().find(|e| e.link == "link2_cover").unwrap();
    assert!(
        matches!(&wedge.geometry, Geometry::Mesh { file, .. } if file.path() == f.root.join("ws/src/demo_description/meshes/wedge.obj")),
        "{:?}",
        wedge.geometry
    );
}

#[test]
fn a_page_embeds_each_mesh_once_and_notes_what_it_skipped() {
    use base64::Engine;
    let f = fixture();
    let (model, vis) = load(&f);
    let mut v = View::new("arm");
    let robot = v
        .add_robot(&model, Isometry3::identity(), &["tool"])
        .unwrap();
    v.add_robot_visuals(robot, &vis).unwrap();
    assert_eq!(v.meshes.len(), 3, "the cube twice is embedded once");
    let pkg = f.root.join("ws/src/demo_description/meshes");
    for (m, (file, format)) in v.meshes.iter().zip([
        ("cube.stl", MeshFormat::Stl),
        ("wedge.obj", MeshFormat::Obj),
        ("block.dae", MeshFormat::Dae),
    ]) {
        let bytes = std::fs::read(pkg.join(file)).unwrap();
        assert_eq!(
            (m.file.as_str(), m.format, m.bytes),
            (file, format, bytes.len() as u64)
        );
        assert_eq!(
            base64::engine::general_purpose::STANDARD
                .decode(&m.base64)
                .unwrap(),
            bytes
        );
    }
    let r = &v.robots[0];
    assert_eq!(r.visuals.len(), 7);
    assert_eq!(
        r.drawn_by_visuals,
        vec![None, Some(0), Some(1)],
        "j3 has a missing mesh"
    );
    // Only j3's link (to the tool) is still a capsule.
    let q = model.home();
    let segs = link_segments(r, &q);
    assert_eq!(segs.len(), 1, "{segs:?}");
    assert!(close(&segs[0].1, &[0.42, 0.0, 0.35], 1e-12), "{segs:?}");
    let note = v
        .notes
        .iter()
        .find(|n| n.contains("missing.stl"))
        .expect("a note");
    assert!(
        note.contains("link 'link3'")
            && note.contains(&pkg.join("missing.stl").display().to_string()),
        "{note}"
    );
    let html = v.to_html().unwrap();
    assert!(html.contains("\"format\":\"dae\""));

    // Over the page's budget (checked before reading: the file is sparse), or not an STL.
    std::fs::File::create(pkg.join("huge.stl"))
        .unwrap()
        .set_len(MESH_BYTES_LIMIT + 1)
        .unwrap();
    std::fs::write(pkg.join("bad.stl"), [7u8; 100]).unwrap();
    for (name, why) in [
        ("huge.stl", "over what the page has left of its 32 MiB"),
        ("bad.stl", "not an STL file: 100 bytes"),
    ] {
        let text = f.text.replacen(
            "package://demo_description/meshes/cube.stl",
            &format!("../meshes/{name}"),
            1,
        );
        let (m, vis) = urdf::load_str_with_visuals(
            &text,
            "arm.urdf",
            &MeshRoots::of_urdf(&f.urdf).unwrap(),
            "base_link",
            &["tool"],
        )
        .unwrap();
        let mut v = View::new("arm");
        let robot = v.add_robot(&m, Isometry3::identity(), &["tool"]).unwrap();
        v.add_robot_visuals(robot, &vis).unwrap();
        let note = v.notes.iter().find(|n| n.contains(name)).expect("a note");
        assert!(
            note.contains(why) && note.contains("link 'link1'"),
            "{note}"
        );
        assert_eq!(v.robots[0].drawn_by_visuals, vec![None, Some(1)], "{name}");
        assert_eq!(v.meshes.len(), 3, "the cube is still embedded for the tool");
    }

    // A visual on a joint the robot lacks is an error, not a panic.
    let mut bad = vis.clone();
    bad.elements[0].parent = Some(99);
    let e = v.add_robot_visuals(robot, &bad).unwrap_err().to_string();
    assert!(
        e.contains("joint 99") && e.contains("link 'base_link'"),
        "{e}"
    );
    let mut bad = vis.clone();
    bad.elements[0].origin.translation.vector.x = f64::NAN;
    let e = v.add_robot_visuals(robot, &bad).unwrap_err().to_string();
    assert!(e.contains("origin is not finite"), "{e}");
    let mut bad = vis.clone();
    bad.elements[0].geometry = Geometry::Box {
        size: [0.1, -0.1, 0.1],
    };
    let e = v.add_robot_visuals(robot, &bad).unwrap_err().to_string();
    assert!(e.contains("box size [0.1, -0.1, 0.1]"), "{e}");
}

/// World points of every drawn visual at `posture`: samples inside what it covers on screen
/// (triangle centres and points between them and their corners; the axis of a cylinder; the
/// centre of a sphere) and along its outline (triangle edges, the rims).
struct Samples {
    inside: Vec<(String, [f64; 3])>,
    outline: Vec<[f64; 3]>,
}

fn samples(f: &Fixture, model: &Model, vis: &Visuals, posture: &[f64]) -> Samples {
    let mut poses = vec![Isometry3::identity(); model.joints.len()];
    model.forward_joints(posture, &mut poses);
    let mut s = Samples {
        inside: Vec::new(),
        outline: Vec::new(),
    };
    for e in &vis.elements {
        let pose = e.parent.map_or(Isometry3::identity(), |p| poses[p]) * e.origin;
        let at = |p: [f64; 3]| {
            let w = pose * Point3::from(p);
            [w.x, w.y, w.z]
        };
        let tris: Vec<Tri> = match &e.geometry {
            Geometry::Mesh { format, scale, .. } => {
                let raw = match format {
                    MeshFormat::Stl => cube(),
                    MeshFormat::Obj => f.wedge.clone(),
                    MeshFormat::Dae => f.block.clone(),
                };
                raw.iter()
                    .map(|t| t.map(|p| [p[0] * scale[0], p[1] * scale[1], p[2] * scale[2]]))
                    .collect()
            }
            Geometry::Box { size } => cube()
                .iter()
                .map(|t| t.map(|p| [p[0] * size[0], p[1] * size[1], p[2] * size[2]]))
                .collect(),
            Geometry::Cylinder { radius, length } => {
                for k in 0..=8 {
                    let z = (k as f64 / 8.0 - 0.5) * length * 0.9;
                    s.inside.push((e.link.clone(), at([0.0, 0.0, z])));
                }
                for k in 0..24 {
                    let a = k as f64 / 24.0 * std::f64::consts::TAU;
                    for z in [-length / 2.0, length / 2.0] {
                        s.outline.push(at([radius * a.cos(), radius * a.sin(), z]));
                    }
                }
                continue;
            }
            Geometry::Sphere { radius } | Geometry::Capsule { radius, .. } => {
                s.inside.push((e.link.clone(), at([0.0; 3])));
                for k in 0..24 {
                    let a = k as f64 / 24.0 * std::f64::consts::TAU;
                    s.outline
                        .push(at([radius * a.cos(), radius * a.sin(), 0.0]));
                    s.outline
                        .push(at([radius * a.cos(), 0.0, radius * a.sin()]));
                    s.outline
                        .push(at([0.0, radius * a.cos(), radius * a.sin()]));
                }
                continue;
            }
        };
        for t in &tris {
            let c = [0, 1, 2].map(|k| (t[0][k] + t[1][k] + t[2][k]) / 3.0);
            s.inside.push((e.link.clone(), at(c)));
            for p in t {
                let q = [0, 1, 2].map(|k| c[k] + 0.6 * (p[k] - c[k]));
                s.inside.push((e.link.clone(), at(q)));
            }
            for (a, b) in [(0, 1), (1, 2), (2, 0)] {
                for i in 0..=10 {
                    let u = i as f64 / 10.0;
                    s.outline
                        .push(at([0, 1, 2].map(|k| t[a][k] + u * (t[b][k] - t[a][k]))));
                }
            }
        }
    }
    s
}

/// The world bounding box of a visual at `posture`, from its vertices (meshes and boxes), or its
/// centre (the other primitives).
fn expected_box(
    f: &Fixture,
    model: &Model,
    e: &bodyschema::kinematics::visual::Visual,
    posture: &[f64],
) -> ([f64; 3], [f64; 3]) {
    let mut poses = vec![Isometry3::identity(); model.joints.len()];
    model.forward_joints(posture, &mut poses);
    let pose = e.parent.map_or(Isometry3::identity(), |p| poses[p]) * e.origin;
    let pts: Vec<[f64; 3]> = match &e.geometry {
        Geometry::Mesh { format, scale, .. } => {
            let raw = match format {
                MeshFormat::Stl => cube(),
                MeshFormat::Obj => f.wedge.clone(),
                MeshFormat::Dae => f.block.clone(),
            };
            raw.iter()
                .flatten()
                .map(|p| [p[0] * scale[0], p[1] * scale[1], p[2] * scale[2]])
                .collect()
        }
        Geometry::Box { size } => cube()
            .iter()
            .flatten()
            .map(|p| [p[0] * size[0], p[1] * size[1], p[2] * size[2]])
            .collect(),
        _ => vec![[0.0; 3]],
    };
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in pts {
        let w = pose * Point3::from(p);
        for k in 0..3 {
            lo[k] = lo[k].min(w[k]);
            hi[k] = hi[k].max(w[k]);
        }
    }
    (lo, hi)
}

fn posture_at(model: &Model, file: &TrajectoryFile, k: usize) -> Vec<f64> {
    let mut q = model.home();
    for (name, v) in file.joints.iter().zip(&file.samples[k].q_rad) {
        q[model.joint_index(name).unwrap()] = *v;
    }
    q
}

fn scene_of(page: &Path) -> serde_json::Value {
    let html = std::fs::read_to_string(page).unwrap();
    let s = html.split("id=\"scene\">").nth(1).unwrap();
    serde_json::from_str(&s[..s.find("</script>").unwrap()].replace("\\u003c", "<")).unwrap()
}

#[test]
fn a_meshed_urdf_page_draws_its_meshes_where_their_vertices_project_and_plays() {
    let f = fixture();
    let out = f.root.join("out");
    std::fs::create_dir_all(&out).unwrap();
    let (traj, direct, page, caps) = (
        out.join("arm.json"),
        out.join("arm-reach.html"),
        out.join("arm.html"),
        out.join("arm-capsules.html"),
    );
    let u = f.urdf.to_str().unwrap();
    bodyschema(&[
        "reach",
        "--urdf",
        u,
        "--base",
        "base_link",
        "--tip",
        "tool",
        "--exact",
        "--target=300,100,200",
        "--trajectory",
        traj.to_str().unwrap(),
        "--view",
        direct.to_str().unwrap(),
    ]);
    bodyschema(&["view", traj.to_str().unwrap(), "-o", page.to_str().unwrap()]);
    bodyschema(&[
        "view",
        traj.to_str().unwrap(),
        "--no-meshes",
        "-o",
        caps.to_str().unwrap(),
    ]);
    for p in [&direct, &page] {
        let s = scene_of(p);
        assert_eq!(s["meshes"].as_array().unwrap().len(), 3, "{}", p.display());
        assert_eq!(s["robots"][0]["visuals"].as_array().unwrap().len(), 7);
        assert!(s["notes"].to_string().contains("missing.stl"));
    }
    let s = scene_of(&caps);
    assert!(s.get("meshes").is_none() && s["robots"][0].get("visuals").is_none());
    let bytes = std::fs::metadata(&page).unwrap().len();
    let mesh_bytes: u64 = scene_of(&page)["meshes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["bytes"].as_u64().unwrap())
        .sum();
    let caps_bytes = std::fs::metadata(&caps).unwrap().len();

    let (model, vis) = load(&f);
    let file = TrajectoryFile::read(&traj).unwrap();
    let mut view = bodyschema::view::reach::view(&model, &file, "x").unwrap();
    view.add_robot_visuals(RobotId(0), &vis).unwrap();
    let camera = view.camera();
    let k = file.samples.len() / 2;
    let posture = posture_at(&model, &file, k);

    let mut b = Browser::start(W, H);
    b.open(&format!(
        "file://{}?t={}",
        page.display(),
        file.samples[k].t
    ));
    b.wait_for(
        "!!window.bodyschemaView && bodyschemaView.frames() >= 1",
        Duration::from_secs(30),
    );
    let load_ms = b.eval("bodyschemaView.loadMs").as_f64().unwrap();
    assert_eq!(b.eval("bodyschemaView.meshErrors"), json!([]));
    b.pump(Duration::from_millis(200));
    keep(&b.screenshot(), "meshed-arm-page.png");
    assert_drawn_at(&mut b, &view.robots[0], &posture, "meshed, mid-reach");

    // three.js puts every visual where the library's kinematics does.
    let drawn = b.eval("bodyschemaView.visuals(0)");
    let drawn = drawn.as_array().unwrap();
    assert_eq!(drawn.len(), vis.elements.len());
    for (d, e) in drawn.iter().zip(&vis.elements) {
        assert_eq!(d["link"], json!(e.link));
        let get = |k: &str| -> [f64; 3] { serde_json::from_value(d[k].clone()).unwrap() };
        let (lo, hi) = expected_box(&f, &model, e, &posture);
        let (dlo, dhi) = (get("min"), get("max"));
        if matches!(e.geometry, Geometry::Mesh { .. } | Geometry::Box { .. }) {
            assert!(
                close(&dlo, &lo, 1e-5) && close(&dhi, &hi, 1e-5),
                "{}: {d} against {lo:?} {hi:?}",
                e.link
            );
        } else {
            let c: Vec<f64> = (0..3).map(|k| (dlo[k] + dhi[k]) / 2.0).collect();
            assert!(
                close(&c, &lo, 1e-5),
                "{}: centre {c:?} against {lo:?}",
                e.link
            );
        }
        assert_eq!(d["opacity"].as_f64(), Some(1.0), "{d}");
    }
    let colours = &drawn[1]["colours"];
    assert_eq!(colours, &json!(["#cc261a"]), "link 1 in its URDF colour");
    assert_eq!(
        drawn[4]["colours"],
        json!(["#0000ff"]),
        "the COLLADA block in its own"
    );
    assert_eq!(
        drawn[3]["colours"],
        json!(["#b8c4d6"]),
        "the wedge in the robot's"
    );

    // The visuals alone: frames, grid, paths and goals off.
    for id in ["show-frames", "show-grid", "show-paths", "show-goals"] {
        b.eval(&format!("document.getElementById('{id}').click()"));
    }
    b.pump(Duration::from_millis(300));
    let shot = b.screenshot();
    keep(&shot, "meshed-arm.png");
    let (w, h) = (W as f64, H as f64);
    let smp = samples(&f, &model, &vis, &posture);
    let inside: Vec<(f64, f64)> = smp
        .inside
        .iter()
        .map(|(_, p)| project(&camera, w, h, *p).unwrap())
        .map(|(x, y, _)| (x, y))
        .collect();
    let inside = on_canvas(&mut b, &inside);
    assert!(inside.len() >= 150, "{} points on the canvas", inside.len());
    let hit = inside
        .iter()
        .filter(|(x, y)| shot.at(*x, *y).is_some_and(|c| far(c, BG) > 30))
        .count();
    assert!(
        hit as f64 >= 0.9 * inside.len() as f64,
        "{hit} of {} points inside the visuals show the robot",
        inside.len()
    );
    // Link 1's cube is red where nothing stands in front of it (its bottom sits on the base's
    // box, its top in the cylinder and the joint): half its points at least.
    let red: Vec<(f64, f64)> = smp
        .inside
        .iter()
        .filter(|(l, _)| l == "link1")
        .map(|(_, p)| project(&camera, w, h, *p).unwrap())
        .map(|(x, y, _)| (x, y))
        .collect();
    let reddish = red
        .iter()
        .filter(|(x, y)| {
            shot.at(*x, *y)
                .is_some_and(|c| c[0] as i32 > c[1] as i32 + 40)
        })
        .count();
    assert!(
        reddish as f64 >= 0.5 * red.len() as f64,
        "{reddish} of {} red",
        red.len()
    );
    // Away from every visual and the one capsule: background.
    let mut near: Vec<(f64, f64, f64)> = smp
        .outline
        .iter()
        .chain(smp.inside.iter().map(|(_, p)| p))
        .map(|p| project(&camera, w, h, *p).unwrap())
        .map(|(x, y, _)| (x, y, 0.0))
        .collect();
    let radius = view.robots[0].link_radius;
    for (a, e) in link_segments(&view.robots[0], &posture) {
        for i in 0..=20 {
            let u = i as f64 / 20.0;
            let p = [0, 1, 2].map(|k| a[k] + u * (e[k] - a[k]));
            let (x, y, depth) = project(&camera, w, h, p).unwrap();
            let px_per_m = h / 2.0 / (0.5 * camera.fov_deg.to_radians()).tan() / depth;
            near.push((x, y, 1.3 * radius * px_per_m));
        }
    }
    assert_background_away(&mut b, &shot, &near, "the visuals");

    // Played, the meshes move.
    b.eval("bodyschemaView.setTime(0)");
    let before = b.eval("bodyschemaView.visuals(0)");
    let first = b.screenshot();
    b.eval("document.getElementById('play').click()");
    b.wait_for("!bodyschemaView.playing()", Duration::from_secs(30));
    let after = b.eval("bodyschemaView.visuals(0)");
    let moved = |i: usize| {
        let g = |v: &serde_json::Value, k: &str| -> Vec<f64> {
            serde_json::from_value(v[i][k].clone()).unwrap()
        };
        (0..3)
            .map(|k| (g(&after, "max")[k] - g(&before, "max")[k]).abs())
            .fold(0.0, f64::max)
    };
    let tool = vis.elements.iter().position(|e| e.link == "tool").unwrap();
    assert!(
        moved(tool) > 0.01,
        "the tool's cube moved {} m",
        moved(tool)
    );
    assert!(moved(0) < 1e-9, "the base's box stayed");
    let last = b.screenshot();
    keep(&last, "meshed-arm-played.png");
    let changed = last
        .rgb
        .iter()
        .zip(&first.rgb)
        .filter(|(a, c)| far(**a, **c) > 12)
        .count();
    assert!(changed > 300, "{changed} pixels changed while playing");

    let errors: Vec<String> = serde_json::from_value(b.eval("bodyschemaView.errors")).unwrap();
    assert!(
        errors.is_empty() && b.errors.is_empty(),
        "{errors:?} {:?}",
        b.errors
    );
    println!(
        "meshed URDF page: {bytes} bytes ({caps_bytes} as capsules); 3 meshes of {mesh_bytes} bytes; load {load_ms:.0} ms; \
         {hit} of {} inside points drawn, {reddish} of {} red",
        inside.len(),
        red.len()
    );
}

#[test]
fn a_translucent_copy_of_a_meshed_robot_gets_see_through_materials_of_its_own() {
    let f = fixture();
    let (model, vis) = load(&f);
    let mut v = View::new("arm, two layers");
    let robot = v
        .add_robot(&model, Isometry3::identity(), &["tool"])
        .unwrap();
    v.add_robot_visuals(robot, &vis).unwrap();
    v.add_motion(
        robot,
        "executed",
        &[0, 1, 2],
        &[0.0, 1.0],
        &[0.0, 0.0, 0.0, 0.5, 0.3, -0.4],
    )
    .unwrap();
    v.add_motion(
        robot,
        "imagined",
        &[0, 1, 2],
        &[0.0, 1.0],
        &[0.0, 0.0, 0.0, -0.5, 0.3, 0.4],
    )
    .unwrap();
    let page = f.root.join("layers.html");
    v.write_html(&page).unwrap();

    let mut b = Browser::start(W, H);
    b.open(&format!("file://{}?t=1", page.display()));
    b.wait_for(
        "!!window.bodyschemaView && bodyschemaView.frames() >= 1",
        Duration::from_secs(30),
    );
    let solid = b.eval("bodyschemaView.visuals(0, 'executed')");
    let ghost = b.eval("bodyschemaView.visuals(0, 'imagined')");
    let (solid, ghost) = (solid.as_array().unwrap(), ghost.as_array().unwrap());
    assert_eq!((solid.len(), ghost.len()), (7, 7));
    for ((s, g), e) in solid.iter().zip(ghost).zip(&vis.elements) {
        assert_eq!(
            (s["opacity"].as_f64(), &s["transparent"]),
            (Some(1.0), &json!(false)),
            "{s}"
        );
        assert!(
            g["transparent"] == json!(true) && g["opacity"].as_f64().unwrap() <= 0.35,
            "{g}"
        );
        if e.link == "tool" {
            assert_ne!(s["min"], g["min"], "the copies' tools stand apart");
        }
    }
    assert_eq!(
        solid[1]["colours"],
        json!(["#cc261a"]),
        "the solid copy keeps its colour"
    );
    // The layer's switch hides the copy, and the pixels where it stood change.
    b.eval("document.getElementById('show-frames').click(); document.getElementById('show-grid').click()");
    b.pump(Duration::from_millis(200));
    let with = b.screenshot();
    b.eval("document.getElementById('show-layer-0').click()");
    b.pump(Duration::from_millis(200));
    let without = b.screenshot();
    keep(&with, "meshed-arm-layers.png");
    let changed = with
        .rgb
        .iter()
        .zip(&without.rgb)
        .filter(|(a, c)| far(**a, **c) > 12)
        .count();
    assert!(
        changed > 300,
        "{changed} pixels changed with the translucent copy hidden"
    );
    let errors: Vec<String> = serde_json::from_value(b.eval("bodyschemaView.errors")).unwrap();
    assert!(
        errors.is_empty() && b.errors.is_empty(),
        "{errors:?} {:?}",
        b.errors
    );
}

/// `serve --web` with a URDF robot serves the live page drawn by its meshes (and by capsules with
/// `--no-meshes`), and stops cleanly on SIGINT.
#[cfg(feature = "service")]
#[test]
fn the_live_page_of_a_urdf_robot_carries_its_meshes() {
    use std::io::{BufRead, BufReader, Read, Write};
    use std::process::{Command, Stdio};
    let f = fixture();
    for no_meshes in [false, true] {
        let port = {
            let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
            l.local_addr().unwrap().port()
        };
        let mut args = vec![
            "serve".to_string(),
            "--urdf".into(),
            f.urdf.display().to_string(),
            "--base=base_link".into(),
            "--tip=tool".into(),
            "--exact".into(),
            format!("--listen=tcp/127.0.0.1:{port}"),
            "--no-multicast".into(),
            "--web=127.0.0.1:0".into(),
        ];
        if no_meshes {
            args.push("--no-meshes".into());
        }
        let mut child = Command::new(env!("CARGO_BIN_EXE_bodyschema"))
            .args(&args)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        let addr = loop {
            let line = lines
                .next()
                .expect("serve ended before naming its web address")
                .unwrap();
            if let Some(a) = line.strip_prefix("web: http://") {
                break a.trim_end_matches('/').to_string();
            }
        };
        let mut s = std::net::TcpStream::connect(&addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        write!(
            s,
            "GET / HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        let mut reply = String::new();
        s.read_to_string(&mut reply).unwrap();
        assert!(
            reply.starts_with("HTTP/1.1 200"),
            "{}",
            &reply[..80.min(reply.len())]
        );
        let html = &reply[reply.find("\r\n\r\n").unwrap() + 4..];
        let dir = f.root.join(format!("live-{no_meshes}"));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("page.html"), html).unwrap();
        let scene = scene_of(&dir.join("page.html"));
        if no_meshes {
            assert!(scene.get("meshes").is_none(), "--no-meshes drew meshes");
            assert!(scene["robots"][0].get("visuals").is_none());
        } else {
            assert_eq!(scene["meshes"].as_array().unwrap().len(), 3);
            assert_eq!(scene["robots"][0]["visuals"].as_array().unwrap().len(), 7);
            assert!(scene["notes"].to_string().contains("missing.stl"));
        }
        let ok = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(ok.success());
        let status = child.wait().unwrap();
        assert!(status.success(), "serve ended with {status} after SIGINT");
    }
}
