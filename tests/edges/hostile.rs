//! The hostile corpus (`tests/fixtures/hostile/cases.toml`) through the binary: every case ends
//! with exit code 2 and a message naming what is wrong, under a 2 GiB address-space limit and a
//! timeout, and writes nothing. Cases too large to keep as files are made here.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// The address-space limit every case runs under (KiB, for `ulimit -v`).
const MEMORY_KIB: u64 = 2 << 20;
const TIMEOUT: Duration = Duration::from_secs(60);

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Corpus {
    case: Vec<Case>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Case {
    what: String,
    args: Vec<String>,
    error: String,
}

/// Runs the binary with `args` under the memory limit; (exit code, stderr, seconds).
fn run_limited(args: &[String]) -> (Option<i32>, String, f64) {
    let quoted: Vec<String> = args
        .iter()
        .map(|a| format!("'{}'", a.replace('\'', "'\\''")))
        .collect();
    let script = format!(
        "ulimit -v {MEMORY_KIB}; exec timeout {} '{}' {}",
        TIMEOUT.as_secs(),
        env!("CARGO_BIN_EXE_bodyschema"),
        quoted.join(" ")
    );
    let t = Instant::now();
    let o = Command::new("sh").arg("-c").arg(script).output().unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
        t.elapsed().as_secs_f64(),
    )
}

fn check(what: &str, args: &[String], needle: &str, out: &Path) {
    let (code, err, secs) = run_limited(args);
    assert_eq!(
        code,
        Some(2),
        "{what}: {args:?} exited {code:?} after {secs:.1} s: {err}"
    );
    assert!(
        err.contains(needle),
        "{what}: stderr {err:?} lacks {needle:?}"
    );
    assert!(!err.contains("panicked"), "{what}: {err}");
    // Numbers echoed are bounded: 1e308 is not printed as 309 digits.
    let longest = err
        .split(|c: char| !c.is_ascii_digit())
        .map(str::len)
        .max()
        .unwrap_or(0);
    assert!(longest < 25, "{what}: a {longest}-digit number in {err:?}");
    let left: Vec<_> = std::fs::read_dir(out).unwrap().collect();
    assert!(left.is_empty(), "{what}: wrote {left:?}");
}

#[test]
fn every_case_of_the_hostile_corpus_is_refused_naming_what_is_wrong() {
    let here = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/hostile");
    let text = std::fs::read_to_string(here.join("cases.toml")).unwrap();
    let corpus: Corpus = toml::from_str(&text).unwrap();
    assert!(corpus.case.len() >= 30);
    for c in &corpus.case {
        let out = tempfile::tempdir().unwrap();
        let args: Vec<String> = c
            .args
            .iter()
            .map(|a| {
                a.replace("{h}", here.to_str().unwrap())
                    .replace("{out}", out.path().to_str().unwrap())
            })
            .collect();
        check(&c.what, &args, &c.error, out.path());
    }
}

#[test]
fn cases_too_large_to_keep_are_refused_too() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    let s = |v: &[&str]| v.iter().map(|a| a.to_string()).collect::<Vec<_>>();
    // 20,000 elements deep: a recursive parser overflows its stack.
    let deep = dir.path().join("deep.urdf");
    let d = 20_000;
    std::fs::write(
        &deep,
        format!(
            "<robot name=\"r\">{}{}</robot>",
            "<a>".repeat(d),
            "</a>".repeat(d)
        ),
    )
    .unwrap();
    check(
        "URDF 20,000 elements deep",
        &s(&[
            "fk",
            "--urdf",
            deep.to_str().unwrap(),
            "--base",
            "a",
            "--tip",
            "b",
            "--joints",
            "0",
        ]),
        "nested more than 64 elements deep",
        &out,
    );
    // A million joints in a bare CSV of two rows.
    let wide = dir.path().join("wide.csv");
    let n = 1_000_000;
    let names: Vec<String> = (0..n).map(|i| format!("j{i}")).collect();
    let row = vec!["0"; n + 3].join(",");
    std::fs::write(
        &wide,
        format!("{},p_x,p_y,p_z\n{row}\n{row}\n", names.join(",")),
    )
    .unwrap();
    let w = wide.to_str().unwrap();
    let o = out.join("w.safetensors");
    let o = o.to_str().unwrap();
    check(
        "a chain of a million joints",
        &s(&["train", "--data", w, "--out", o]),
        "for 6000003 numbers to learn",
        &out,
    );
    check(
        "a network over a million inputs",
        &s(&["train", "--kind", "mlp", "--data", w, "--out", o]),
        "a network holds at most 100000000",
        &out,
    );
}

#[test]
fn special_files_and_lying_headers_are_refused_before_reading() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    let s = |v: &[&str]| v.iter().map(|a| a.to_string()).collect::<Vec<_>>();
    // Opening a FIFO waits for a writer: refused unopened (the timeout would end a hang).
    let fifo = dir.path().join("schema.safetensors");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    let f = fifo.to_str().unwrap();
    check(
        "a FIFO as a schema",
        &s(&["eval-schema", "--schema", f]),
        &format!("{f} is a FIFO, not a schema file: not read"),
        &out,
    );
    check(
        "a folder as a schema",
        &s(&["eval-schema", "--schema", out.to_str().unwrap()]),
        "is a directory, not a schema file",
        &out,
    );
    // A header claiming more than the file holds.
    let short = dir.path().join("short.safetensors");
    let mut bytes = 1000u64.to_le_bytes().to_vec();
    bytes.extend(b"{\"x\":1}");
    std::fs::write(&short, bytes).unwrap();
    check(
        "a header longer than its file",
        &s(&["eval-schema", "--schema", short.to_str().unwrap()]),
        "not a valid safetensors file (truncated or corrupt?): its header claims 1000 bytes, but the \
         file holds 15 in all",
        &out,
    );
}

/// A URDF's meshes through the binary: read only from its package, the ROS package folders of
/// the environment and `--mesh-root`, for `reach --view` and `view` alike.
#[test]
fn a_urdf_reads_meshes_only_from_its_mesh_roots_through_the_binary() {
    const MARKER: &str = "SECRET-91c2-do-not-embed";
    let dir = tempfile::tempdir().unwrap();
    let top = std::fs::canonicalize(dir.path()).unwrap();
    let stl = |p: &Path, text: &str| {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, format!("solid {text}\nendsolid {text}\n")).unwrap();
    };
    let pkg = top.join("demo_description");
    stl(&pkg.join("meshes/own.stl"), "own");
    stl(&top.join("secret.obj"), MARKER);
    stl(&top.join("ws/src/arm_meshes/meshes/a.stl"), "arm");
    stl(&top.join("install/share/hand_meshes/h.stl"), "hand");
    stl(&top.join("extra/e.stl"), "extra");
    let extra = top.join("extra/e.stl");
    let visual =
        |f: &str| format!("<visual><geometry><mesh filename=\"{f}\"/></geometry></visual>");
    let visuals: String = [
        "../meshes/own.stl",
        "../../secret.obj",
        "package://arm_meshes/meshes/a.stl",
        "package://hand_meshes/h.stl",
        extra.to_str().unwrap(),
    ]
    .map(visual)
    .concat();
    let limit = r#"<limit lower="-2" upper="2" effort="1" velocity="1"/>"#;
    let urdf = pkg.join("urdf/arm.urdf");
    std::fs::create_dir_all(urdf.parent().unwrap()).unwrap();
    std::fs::write(
        &urdf,
        format!(
            r#"<robot name="arm">
  <link name="base_link"/> <link name="link1">{visuals}</link> <link name="link2"/> <link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="link1"/>
    <axis xyz="0 0 1"/>{limit}</joint>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>{limit}</joint>
  <joint name="t" type="fixed"><parent link="link2"/><child link="tool"/><origin xyz="0.3 0 0"/></joint>
</robot>"#
        ),
    )
    .unwrap();
    let u = urdf.to_str().unwrap();
    let traj = top.join("arm.json");
    // The page's meshes (by file name) and its notes.
    let run = |args: &[&str], env: &[(&str, &Path)], page: &Path| -> (Vec<String>, String) {
        let mut c = Command::new(env!("CARGO_BIN_EXE_bodyschema"));
        c.args(args)
            .env_remove("ROS_PACKAGE_PATH")
            .env_remove("AMENT_PREFIX_PATH");
        for (k, v) in env {
            c.env(k, v);
        }
        let o = c.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{args:?}: {err}");
        let html = std::fs::read_to_string(page).unwrap();
        assert!(
            !html.contains(MARKER),
            "{args:?}: the secret is in the page"
        );
        let scene = html.split("id=\"scene\">").nth(1).unwrap();
        let scene: serde_json::Value = serde_json::from_str(
            &scene[..scene.find("</script>").unwrap()].replace("\\u003c", "<"),
        )
        .unwrap();
        let meshes = scene["meshes"]
            .as_array()
            .map(|m| {
                m.iter()
                    .map(|m| m["file"].as_str().unwrap().to_string())
                    .collect()
            })
            .unwrap_or_default();
        (meshes, scene["notes"].to_string())
    };
    let reach = |page: &Path, more: &[&str], env: &[(&str, &Path)]| {
        let p = page.to_str().unwrap();
        let t = traj.to_str().unwrap();
        let mut args = vec![
            "reach",
            "--urdf",
            u,
            "--base",
            "base_link",
            "--tip",
            "tool",
            "--exact",
            "--target=250,50,280",
            "--trajectory",
            t,
            "--view",
            p,
        ];
        args.extend(more);
        run(&args, env, page)
    };
    let page = top.join("plain.html");
    let (meshes, notes) = reach(&page, &[], &[]);
    assert_eq!(meshes, ["own.stl"], "{notes}");
    for (mesh, why) in [
        ("../../secret.obj", "lies outside the robot's mesh roots"),
        (
            "package://arm_meshes/meshes/a.stl",
            "package 'arm_meshes' not found",
        ),
        (
            "package://hand_meshes/h.stl",
            "package 'hand_meshes' not found",
        ),
        (
            extra.to_str().unwrap(),
            "lies outside the robot's mesh roots",
        ),
    ] {
        let named = notes
            .split("\",\"")
            .find(|n| n.contains(&format!("mesh {mesh} of link 'link1'")))
            .unwrap_or_else(|| panic!("no note names {mesh}: {notes}"));
        assert!(named.contains(why), "{named}");
    }
    // The ROS package folders of the environment, then a named root as well.
    let ws = top.join("ws/src");
    let prefix = top.join("install");
    let env: [(&str, &Path); 2] = [("ROS_PACKAGE_PATH", &ws), ("AMENT_PREFIX_PATH", &prefix)];
    let (meshes, notes) = reach(&top.join("ros.html"), &[], &env);
    assert_eq!(meshes, ["own.stl", "a.stl", "h.stl"], "{notes}");
    let root = top.join("extra");
    let r = root.to_str().unwrap();
    let (meshes, notes) = reach(&top.join("rooted.html"), &["--mesh-root", r], &env);
    assert_eq!(meshes, ["own.stl", "a.stl", "h.stl", "e.stl"], "{notes}");
    assert!(notes.contains("secret.obj"), "{notes}");
    // `view` of the recorded reach reads the same roots.
    let viewed = top.join("viewed.html");
    let v = viewed.to_str().unwrap();
    let t = traj.to_str().unwrap();
    let (meshes, _) = run(&["view", t, "-o", v, "--mesh-root", r], &[], &viewed);
    assert_eq!(meshes, ["own.stl", "e.stl"]);
    // A root that is not there is an error naming it.
    let o = Command::new(env!("CARGO_BIN_EXE_bodyschema"))
        .args(["view", t, "-o", v, "--mesh-root", "/no/such/root"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--mesh-root") && err.contains("/no/such/root"),
        "{err}"
    );
}
