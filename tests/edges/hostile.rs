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
