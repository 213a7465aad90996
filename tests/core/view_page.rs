//! The self-contained 3D page as text: nothing in a scene can end a script element early.

use bodyschema::view::View;

/// The text of the page's `<script id="scene">` element.
fn scene_element(page: &str) -> &str {
    let scene = page.split("id=\"scene\">").nth(1).expect("a scene element");
    &scene[..scene.find("</script>").expect("the scene element ends")]
}

#[test]
fn nothing_in_the_scene_can_close_its_script_element() {
    let mut v = View::new("a <b> & \"c\" </script><!--");
    v.note("</script><script>alert(1)</script>");
    let page = v.to_html().unwrap();
    assert!(page.contains("<title>a &lt;b&gt; &amp; &quot;c&quot; &lt;/script&gt;&lt;!--</title>"));
    let scene = scene_element(&page);
    assert!(!scene.contains('<'), "{scene}");
    let json: serde_json::Value = serde_json::from_str(scene).unwrap();
    assert_eq!(json["title"], "a <b> & \"c\" </script><!--");
    assert_eq!(json["notes"][0], "</script><script>alert(1)</script>");
}

#[test]
fn the_page_has_its_three_scripts_and_no_other_end_of_script() {
    // The scene, three.js and the viewer: a `</script` inside the vendored code would end its
    // element early and break the page.
    let page = View::new("empty").to_html().unwrap();
    assert_eq!(page.matches("<script").count(), 3);
    assert_eq!(page.matches("</script").count(), 3);
}

/// Meshes in a page come only from the robot's mesh roots: the attacks of a hostile URDF (a link
/// out of the robot's folder, `..`, an absolute path, `file://`, `package://NAME/..`, a FIFO, a
/// folder, a device) put nothing of the file they name in the page, and its note names the mesh.
mod meshes {
    use std::path::{Path, PathBuf};
    use std::sync::mpsc;
    use std::time::Duration;

    use bodyschema::kinematics::urdf;
    use bodyschema::kinematics::visual::{MeshRoots, Visuals};
    use bodyschema::view::View;
    use nalgebra::Isometry3;

    const MARKER: &str = "SECRET-7f3a-do-not-embed";

    /// One joint, its link drawn by `filename`.
    fn urdf_text(filename: &str) -> String {
        format!(
            r#"<robot name="r">
  <link name="base_link"/>
  <link name="link1"><visual><geometry><mesh filename="{filename}"/></geometry></visual></link>
  <link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="link1"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="t" type="fixed"><parent link="link1"/><child link="tool"/>
    <origin xyz="0.2 0 0"/></joint>
</robot>"#
        )
    }

    /// An ASCII STL (a valid OBJ too: it is UTF-8 text) holding `text`.
    fn stl(text: &str) -> String {
        format!("solid {text}\nendsolid {text}\n")
    }

    fn base64(bytes: &[u8]) -> String {
        use base64::Engine;
        base64::engine::general_purpose::STANDARD.encode(bytes)
    }

    /// A temporary folder with the robot's package `demo_description` (urdf/ beside meshes/,
    /// no package.xml) and, outside it, secret.obj, secret.stl and a folder of secrets.
    struct Tree {
        _dir: tempfile::TempDir,
        top: PathBuf,
        pkg: PathBuf,
        urdf_dir: PathBuf,
    }

    fn tree() -> Tree {
        let dir = tempfile::tempdir().unwrap();
        let top = std::fs::canonicalize(dir.path()).unwrap();
        let pkg = top.join("demo_description");
        let urdf_dir = pkg.join("urdf");
        std::fs::create_dir_all(&urdf_dir).unwrap();
        std::fs::create_dir_all(pkg.join("meshes")).unwrap();
        std::fs::write(pkg.join("meshes/part.stl"), stl("part")).unwrap();
        for f in ["secret.obj", "secret.stl"] {
            std::fs::write(top.join(f), stl(MARKER)).unwrap();
        }
        std::fs::create_dir(top.join("secrets")).unwrap();
        std::fs::write(top.join("secrets/key.obj"), stl(MARKER)).unwrap();
        Tree {
            _dir: dir,
            top,
            pkg,
            urdf_dir,
        }
    }

    fn visuals(filename: &str, roots: &MeshRoots) -> Visuals {
        urdf::load_str_with_visuals(
            &urdf_text(filename),
            "r.urdf",
            roots,
            "base_link",
            &["tool"],
        )
        .unwrap()
        .1
    }

    /// The page of the robot drawn by `vis`, and its view.
    fn page(vis: &Visuals) -> (View, String) {
        let model = urdf::load_str(&urdf_text("x.stl"), "r.urdf", "base_link", &["tool"]).unwrap();
        let mut v = View::new("r");
        let robot = v
            .add_robot(&model, Isometry3::identity(), &["tool"])
            .unwrap();
        v.add_robot_visuals(robot, vis).unwrap();
        let html = v.to_html().unwrap();
        (v, html)
    }

    /// Refused: nothing embedded, nothing of the secret in the page, and the note names the
    /// mesh and says `why`.
    fn assert_refused(t: &Tree, filename: &str, roots: &MeshRoots, why: &str) {
        let vis = visuals(filename, roots);
        assert!(vis.elements.is_empty(), "{filename}: {:?}", vis.elements);
        let (v, html) = page(&vis);
        assert!(v.meshes.is_empty(), "{filename} was embedded");
        let secret = std::fs::read(t.top.join("secret.obj")).unwrap();
        assert!(
            !html.contains(MARKER) && !html.contains(&base64(&secret)),
            "{filename}: the secret is in the page"
        );
        let note = v
            .notes
            .iter()
            .find(|n| n.contains(&format!("mesh {filename} of link 'link1'")))
            .unwrap_or_else(|| panic!("{filename}: no note naming it in {:?}", v.notes));
        assert!(note.contains(why), "{filename}: {note}");
        assert!(!note.contains(MARKER));
    }

    /// Drawn: the mesh embedded is the file `want`.
    fn assert_drawn(filename: &str, roots: &MeshRoots, want: &Path) {
        let vis = visuals(filename, roots);
        assert!(vis.skipped.is_empty(), "{filename}: {:?}", vis.skipped);
        let (v, _) = page(&vis);
        assert_eq!(v.meshes.len(), 1, "{filename}: {:?}", v.notes);
        let bytes = std::fs::read(want).unwrap();
        assert_eq!(v.meshes[0].base64, base64(&bytes), "{filename}");
    }

    #[test]
    fn a_mesh_outside_the_robots_roots_is_never_read_into_the_page() {
        let t = tree();
        let roots = MeshRoots::of_folder(&t.urdf_dir).unwrap();
        assert_eq!(roots.roots(), std::slice::from_ref(&t.pkg));
        let outside = "lies outside the robot's mesh roots";
        // A link inside the package to a file outside it, or to a folder outside it.
        std::os::unix::fs::symlink(t.top.join("secret.obj"), t.pkg.join("meshes/evil.obj"))
            .unwrap();
        std::os::unix::fs::symlink(t.top.join("secrets"), t.pkg.join("meshes/more")).unwrap();
        let secret = t.top.join("secret.obj");
        for filename in [
            "../meshes/evil.obj".to_string(),
            "package://demo_description/meshes/evil.obj".to_string(),
            "../meshes/more/key.obj".to_string(),
            "../../secret.obj".to_string(),
            secret.display().to_string(),
            format!("file://{}", secret.display()),
            "package://demo_description/../secret.stl".to_string(),
            "package://x/../secret.stl".to_string(),
            "package://demo_description/meshes/../../secret.stl".to_string(),
        ] {
            assert_refused(&t, &filename, &roots, outside);
        }
        // The link's target is named, so the note says where it led.
        let v = visuals("../meshes/evil.obj", &roots);
        assert!(
            v.skipped[0]
                .reason
                .contains(&format!("(which is {})", secret.display())),
            "{}",
            v.skipped[0].reason
        );
        // A root the user names widens what may be read: then the same secret is drawn.
        let wider = roots.clone().with_root(&t.top).unwrap();
        assert_drawn("../../secret.obj", &wider, &secret);
    }

    #[test]
    fn a_fifo_a_folder_or_a_device_as_a_mesh_is_named_as_such_and_never_opened() {
        let t = tree();
        let meshes = t.pkg.join("meshes");
        let fifo = meshes.join("pipe.stl");
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(made.success());
        std::fs::create_dir(meshes.join("folder.stl")).unwrap();
        std::os::unix::fs::symlink("/dev/zero", meshes.join("zero.stl")).unwrap();
        // /dev among the roots, so that the device is refused as a device, not as outside.
        let roots = MeshRoots::of_folder(&t.urdf_dir)
            .unwrap()
            .with_root(Path::new("/dev"))
            .unwrap();
        // Opening a FIFO for reading waits for a writer: run where a hang is seen.
        let (tx, rx) = mpsc::channel();
        let r = roots.clone();
        std::thread::spawn(move || {
            let _ = tx.send(visuals("../meshes/pipe.stl", &r));
        });
        let vis = rx
            .recv_timeout(Duration::from_secs(20))
            .expect("the FIFO was opened and waited on");
        assert!(
            vis.skipped[0]
                .reason
                .contains("pipe.stl is a FIFO, not a mesh file"),
            "{}",
            vis.skipped[0].reason
        );
        assert_refused(&t, "../meshes/pipe.stl", &roots, "is a FIFO");
        assert_refused(&t, "../meshes/folder.stl", &roots, "is a directory");
        assert_refused(&t, "../meshes/zero.stl", &roots, "is a character device");
        // Missing is still "no such file".
        assert_refused(&t, "../meshes/gone.stl", &roots, "gone.stl: no such file");
    }

    #[test]
    fn meshes_under_the_roots_are_drawn_in_the_common_layouts() {
        let t = tree();
        let part = t.pkg.join("meshes/part.stl");
        // urdf/ beside meshes/, no package.xml: the package is the urdf folder's parent, by a
        // relative path, package://, an absolute path, file:// or a link inside the package.
        let roots = MeshRoots::of_folder(&t.urdf_dir).unwrap();
        std::os::unix::fs::symlink("part.stl", t.pkg.join("meshes/alias.stl")).unwrap();
        for filename in [
            "../meshes/part.stl".to_string(),
            "package://demo_description/meshes/part.stl".to_string(),
            part.display().to_string(),
            format!("file://{}", part.display()),
            "../meshes/alias.stl".to_string(),
        ] {
            assert_drawn(&filename, &roots, &part);
        }
        // A URDF in a folder not named urdf: its folder is the package, and ../ leaves it.
        let flat = t.pkg.join("robots");
        std::fs::create_dir(&flat).unwrap();
        std::fs::write(flat.join("flat.stl"), stl("flat")).unwrap();
        let roots = MeshRoots::of_folder(&flat).unwrap();
        assert_eq!(roots.roots(), std::slice::from_ref(&flat));
        assert_drawn("flat.stl", &roots, &flat.join("flat.stl"));
        assert_refused(
            &t,
            "../meshes/part.stl",
            &roots,
            "lies outside the robot's mesh roots",
        );
        // With a package.xml above it, the package is that folder, however deep the URDF.
        std::fs::write(t.pkg.join("package.xml"), "<package/>").unwrap();
        let deep = t.pkg.join("robots/arm/v2");
        std::fs::create_dir_all(&deep).unwrap();
        let roots = MeshRoots::of_folder(&deep).unwrap();
        assert_eq!(roots.roots(), std::slice::from_ref(&t.pkg));
        assert_drawn("../../../meshes/part.stl", &roots, &part);
        assert_drawn("package://demo_description/meshes/part.stl", &roots, &part);
        assert_refused(&t, "../../../../secret.obj", &roots, "outside");
    }

    #[test]
    fn package_urls_are_found_in_the_ros_package_folders() {
        let t = tree();
        // Another package in a ROS 1 workspace folder, and one in an ament install prefix.
        let src = t.top.join("ws/src");
        std::fs::create_dir_all(src.join("arm_meshes/meshes")).unwrap();
        std::fs::write(src.join("arm_meshes/meshes/a.stl"), stl("a")).unwrap();
        let prefix = t.top.join("install");
        std::fs::create_dir_all(prefix.join("share/hand_meshes")).unwrap();
        std::fs::write(prefix.join("share/hand_meshes/h.stl"), stl("h")).unwrap();
        let base = MeshRoots::of_folder(&t.urdf_dir).unwrap();
        for filename in [
            "package://arm_meshes/meshes/a.stl",
            "package://hand_meshes/h.stl",
        ] {
            assert_refused(&t, filename, &base, "not found");
        }
        let ros = std::env::join_paths([t.top.join("nowhere"), src.clone()]).unwrap();
        let ament = std::env::join_paths([prefix.clone()]).unwrap();
        let roots = base
            .clone()
            .with_ros_paths(Some(ros.as_os_str()), Some(ament.as_os_str()));
        assert_eq!(
            roots.roots(),
            [t.pkg.clone(), src.clone(), prefix.join("share")],
            "the missing entry is left out"
        );
        assert_drawn(
            "package://arm_meshes/meshes/a.stl",
            &roots,
            &src.join("arm_meshes/meshes/a.stl"),
        );
        assert_drawn(
            "package://hand_meshes/h.stl",
            &roots,
            &prefix.join("share/hand_meshes/h.stl"),
        );
        // An absolute path under a ROS root is fine too; out of one by `..` it is not.
        let a = src.join("arm_meshes/meshes/a.stl");
        assert_drawn(&a.display().to_string(), &roots, &a);
        assert_refused(
            &t,
            "package://arm_meshes/../../../secret.stl",
            &roots,
            "outside",
        );
        // A named root holds packages as well.
        let named = base.with_root(&src).unwrap();
        assert_drawn("package://arm_meshes/meshes/a.stl", &named, &a);
        let e = MeshRoots::of_folder(&t.urdf_dir)
            .unwrap()
            .with_root(&t.top.join("secret.obj"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("secret.obj: not a folder"), "{e}");
    }
}
