//! Files are written atomically and only ever replace regular files.

use std::os::unix::fs::FileTypeExt;
use std::path::Path;

use std::collections::BTreeMap;

use bodyschema::io::trajectory::{FORMAT, RobotSource, Sample, TrajectoryFile};
use bodyschema::io::write_atomic;

#[test]
fn a_device_stays_a_device_and_gets_no_sidecar() {
    let null = Path::new("/dev/null");
    let sidecar_existed = Path::new("/dev/null.json").exists();
    write_atomic(null, b"bytes").unwrap();
    let c = common_chain();
    let data = bodyschema::babble::babble(
        &c,
        &bodyschema::babble::BabbleParams {
            samples: 5,
            ..Default::default()
        },
    )
    .unwrap();
    data.write(null).unwrap();
    assert!(
        std::fs::metadata(null)
            .unwrap()
            .file_type()
            .is_char_device()
    );
    if !sidecar_existed {
        assert!(!Path::new("/dev/null.json").exists());
    }
}

#[test]
fn a_symbolic_link_is_followed_and_kept() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("real.csv");
    std::fs::write(&file, "old").unwrap();
    let link = dir.path().join("link.csv");
    std::os::unix::fs::symlink("real.csv", &link).unwrap();
    write_atomic(&link, b"new").unwrap();
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink()
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "new");
    // A dangling link creates the file it names.
    let dangling = dir.path().join("dangling");
    std::os::unix::fs::symlink("made.csv", &dangling).unwrap();
    write_atomic(&dangling, b"made").unwrap();
    assert_eq!(
        std::fs::read_to_string(dir.path().join("made.csv")).unwrap(),
        "made"
    );
}

#[test]
fn a_replaced_file_keeps_its_mode_written_through_a_link_or_not() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    let secret = dir.path().join("secret.json");
    std::fs::write(&secret, "old").unwrap();
    std::fs::set_permissions(&secret, std::fs::Permissions::from_mode(0o600)).unwrap();
    let link = dir.path().join("link.json");
    std::os::unix::fs::symlink("secret.json", &link).unwrap();
    write_atomic(&link, b"new").unwrap();
    assert_eq!(std::fs::read_to_string(&secret).unwrap(), "new");
    assert_eq!(mode(&secret), 0o600, "written through the link");
    write_atomic(&secret, b"newer").unwrap();
    assert_eq!(mode(&secret), 0o600, "written directly");
    // Wider than the umask lets a new file be: kept too.
    std::fs::set_permissions(&secret, std::fs::Permissions::from_mode(0o664)).unwrap();
    write_atomic(&secret, b"newest").unwrap();
    assert_eq!(mode(&secret), 0o664);
    // A temporary file left at the writer's name (or a link planted there) is replaced, not
    // written through.
    let victim = dir.path().join("victim");
    std::fs::write(&victim, "untouched").unwrap();
    let tmp = dir
        .path()
        .join(format!(".secret.json.tmp-{}", std::process::id()));
    std::os::unix::fs::symlink(&victim, &tmp).unwrap();
    write_atomic(&secret, b"last").unwrap();
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "untouched");
    assert_eq!(std::fs::read_to_string(&secret).unwrap(), "last");
    assert!(!tmp.exists());
}

#[test]
fn a_directory_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let e = write_atomic(dir.path(), b"x").unwrap_err().to_string();
    assert!(
        e.contains("is a directory") && e.contains("refusing"),
        "{e}"
    );
}

fn common_chain() -> bodyschema::kinematics::Chain {
    bodyschema::kinematics::Chain::named(
        bodyschema::kinematics::builtin::load("staubli-tx90l").unwrap(),
        "arm",
    )
    .unwrap()
}

/// A small trajectory file with every optional field.
fn file() -> TrajectoryFile {
    TrajectoryFile {
        format: FORMAT.into(),
        robot: Some(RobotSource::Builtin {
            builtin: "icub".into(),
        }),
        knowledge: Some("exact".into()),
        joints: vec!["a".into(), "b".into()],
        points: vec!["p".into()],
        targets_mm: BTreeMap::from([("p".to_string(), [1.0, 2.0, 3.0])]),
        trusted_box_mm: BTreeMap::from([("p".to_string(), [0.0, 1.0, 0.0, 1.0, 0.0, 1.0])]),
        samples: vec![
            Sample {
                t: 0.0,
                q_rad: vec![0.0, 0.1],
                points_mm: BTreeMap::from([("p".to_string(), [0.0, 0.0, 0.0])]),
            },
            Sample {
                t: 0.5,
                q_rad: vec![0.2, 0.1],
                points_mm: BTreeMap::from([("p".to_string(), [1.0, 2.0, 3.0])]),
            },
        ],
    }
}

#[test]
fn a_file_reads_back_as_written_and_bad_fields_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.json");
    let f = file();
    f.write(&path).unwrap();
    assert_eq!(TrajectoryFile::read(&path).unwrap(), f);

    let mut g = f.clone();
    g.samples[1].t = -1.0;
    g.write(&path).unwrap();
    let e = TrajectoryFile::read(&path).unwrap_err().to_string();
    assert!(e.contains("samples[1].t"), "{e}");
    let mut g = f.clone();
    g.samples[0].q_rad.pop();
    g.write(&path).unwrap();
    let e = TrajectoryFile::read(&path).unwrap_err().to_string();
    assert!(e.contains("samples[0].q_rad: 1 values for 2 joints"), "{e}");
    std::fs::write(
        &path,
        r#"{"format":"bodyschema-trajectory/1","joints":[],"points":[],"samples":[{"t":"x"}]}"#,
    )
    .unwrap();
    let e = TrajectoryFile::read(&path).unwrap_err().to_string();
    assert!(e.contains("samples[0].t"), "{e}");
}
