//! Every parser of user input, fed hostile text: it answers with a value or an error, never a
//! panic, and what it accepts is within the limits the docs give. Mutated copies of valid
//! documents reach deep into each parser; arbitrary text covers the rest. Seeded, so every run
//! tries the same cases.

use bodyschema::observe::camera::Camera;
use bodyschema::observe::real_body::RealBody;
use bodyschema::pmp::task_file::Task;
#[cfg(feature = "service")]
use bodyschema::service::protocol::{ImagineRequest, JointStates, ReachRequest, parse};
use bodyschema::tasks::geometry::in_scene;
use bodyschema::tasks::scene::Scene;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use std::path::Path;

fn config() -> Config {
    Config {
        cases: 200,
        rng_seed: RngSeed::Fixed(18_022),
        failure_persistence: None,
        ..Config::default()
    }
}

/// Values that have broken parsers: overflow, NaN, huge counts, wrong types, nesting.
const HOSTILE: [&str; 14] = [
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "-inf",
    "0",
    "-1",
    "1e-320",
    "99999999999999999999",
    "\"x\"",
    "[]",
    "[1, 2, 3, 4]",
    "{}",
    "[[[[[[[[1]]]]]]]]",
];

/// A valid document with one mutation: a number or word, from a random character of it on,
/// replaced by a hostile value; a cut; or a line repeated.
fn mutated(doc: &'static str) -> impl Strategy<Value = String> {
    (0..3usize, any::<prop::sample::Index>(), 0..HOSTILE.len()).prop_map(move |(how, at, h)| {
        let tokens: Vec<(usize, &str)> = doc
            .match_indices(|c: char| c.is_ascii_alphanumeric() || c == '.' || c == '-')
            .collect();
        match how {
            0 if !tokens.is_empty() => {
                let (i, _) = tokens[at.index(tokens.len())];
                let end = doc[i..]
                    .find(|c: char| !(c.is_ascii_alphanumeric() || c == '.' || c == '-'))
                    .map_or(doc.len(), |e| i + e);
                format!("{}{}{}", &doc[..i], HOSTILE[h], &doc[end..])
            }
            1 => {
                let mut cut = at.index(doc.len() + 1);
                while !doc.is_char_boundary(cut) {
                    cut -= 1;
                }
                doc[..cut].to_string()
            }
            _ => {
                let lines: Vec<&str> = doc.lines().collect();
                let k = at.index(lines.len());
                let mut v = lines.clone();
                v.insert(k, lines[k]);
                v.join("\n")
            }
        }
    })
}

const SCENE: &str = include_str!("../../examples/scenes/staubli-crowded.toml");
const REAL: &str = include_str!("../../examples/real/icub-real.toml");
const CAMERA: &str = include_str!("../../examples/real/camera-2deg-20mm.toml");
const TASK: &str = include_str!("../../examples/tasks/icub-reach-from-above.toml");
const URDF: &str = include_str!("../fixtures/urdf/ur5.urdf");
#[cfg(feature = "service")]
const REACH: &str = r#"{"targets": {"r_palm": [-300, 50, 20]}, "tau_s": 1.0, "restarts": 5,
"tolerance_mm": 1.0, "start_rad": [0, 0, 0, -1.4, 0.8, 0.3, 1.2, 0, 0, 0]}"#;
const ROBOT: &str = include_str!("../../robots/staubli-tx90l.toml");
const DATA: &str = include_str!("../fixtures/data/icub-12.csv");
const SCHEMA: &[u8] = include_bytes!("../../schemas/icub-right_arm_torso-chain.safetensors");
#[cfg(feature = "service")]
const IMAGINE: &str = r#"{"target_mm": [-300, 50, 20], "tau_s": 2.0}"#;
#[cfg(feature = "service")]
const JOINTS: &str = r#"{"name": ["r_elbow", "r_wrist_pitch"], "position_rad": [0.5, 0.1]}"#;

/// The shipped chain schema's JSON header.
fn schema_header() -> &'static str {
    let n = u64::from_le_bytes(SCHEMA[..8].try_into().unwrap()) as usize;
    std::str::from_utf8(&SCHEMA[8..8 + n]).unwrap()
}

fn scene_within_limits(s: &Scene) -> bool {
    let mut v = vec![
        s.table_z_mm,
        s.fuse.diameter_mm,
        s.fuse_box.hole_diameter_mm,
    ];
    v.extend(s.fuse.position_mm);
    v.extend(s.fuse_box.position_mm);
    v.extend(s.fuse_box.size_mm);
    v.iter().all(|x| in_scene(*x))
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn scenes(text in prop_oneof![mutated(SCENE), ".{0,400}"]) {
        if let Ok(s) = Scene::parse(&text) {
            prop_assert!(scene_within_limits(&s));
        }
    }

    #[test]
    fn real_bodies_and_cameras(body in mutated(REAL), cam in mutated(CAMERA), junk in ".{0,200}") {
        let _ = RealBody::parse(&body, Path::new("body.toml"));
        let _ = RealBody::parse(&junk, Path::new("body.toml"));
        let _ = Camera::parse(&cam, "camera.toml");
        let _ = Camera::parse(&junk, "camera.toml");
    }

    #[test]
    fn task_files(text in prop_oneof![mutated(TASK), ".{0,300}"]) {
        let _ = Task::parse(&text, Path::new("task.toml"));
    }

    #[test]
    fn urdf_files(text in prop_oneof![mutated(URDF), ".{0,300}"]) {
        let _ = bodyschema::kinematics::urdf::load_str(&text, "robot.urdf", "base_link", &["tool0"]);
    }

    #[test]
    fn robot_files(text in prop_oneof![mutated(ROBOT), ".{0,300}"]) {
        if let Ok(f) = bodyschema::kinematics::robot_file::RobotFile::parse(&text, "robot.toml") {
            // A file that parses builds a valid model or says why not.
            if let Ok(m) = f.build(None, "robot.toml") {
                prop_assert!(m.validate().is_ok());
            }
        }
    }

    #[test]
    fn data_sets(text in prop_oneof![mutated(DATA), ".{0,300}"]) {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("d.csv");
        std::fs::write(&f, &text).unwrap();
        if let Ok(d) = bodyschema::babble::Dataset::read(&f) {
            for i in 0..d.len() {
                prop_assert!(d.positions_of(i).iter().all(|v| v.is_finite()));
            }
        }
    }

    #[test]
    fn schema_files(
        header in mutated(schema_header()),
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..4),
    ) {
        // The header (JSON, with the metadata) mutated as text, then bytes of the whole file
        // flipped: a schema loads, or the error names the file.
        let data = &SCHEMA[8 + schema_header().len()..];
        let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(data);
        for (at, b) in flips {
            let i = at.index(bytes.len());
            bytes[i] = b;
        }
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("s.safetensors");
        std::fs::write(&f, &bytes).unwrap();
        if let Err(e) = bodyschema::schema::Schema::load(&f) {
            prop_assert!(e.to_string().contains("s.safetensors"), "{e}");
        }
    }

    #[cfg(feature = "service")]
    #[test]
    fn service_requests(
        reach in mutated(REACH),
        imagine in mutated(IMAGINE),
        joints in mutated(JOINTS),
        junk in proptest::collection::vec(any::<u8>(), 0..300),
    ) {
        let _ = parse::<ReachRequest>(reach.as_bytes());
        let _ = parse::<ImagineRequest>(imagine.as_bytes());
        let _ = parse::<JointStates>(joints.as_bytes());
        let _ = parse::<ReachRequest>(&junk);
    }
}
