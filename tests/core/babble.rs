//! Motor babbling: reproducible, inside the limits, inside the workspace box, readable back.

use crate::common;

use bodyschema::babble::{Aabb, BabbleParams, Dataset, babble};
use common::*;

fn params(samples: usize, seed: u64) -> BabbleParams {
    BabbleParams {
        samples,
        seed,
        ..BabbleParams::default()
    }
}

#[test]
fn same_seed_writes_byte_identical_files_whatever_the_thread_count() {
    let c = chain("icub", "right_arm_torso");
    let dir = tempfile::tempdir().unwrap();
    let (a, b, other) = (
        dir.path().join("a.csv"),
        dir.path().join("b.csv"),
        dir.path().join("c.csv"),
    );
    babble(&c, &params(5000, 42)).unwrap().write(&a).unwrap();
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    one_thread
        .install(|| babble(&c, &params(5000, 42)))
        .unwrap()
        .write(&b)
        .unwrap();
    babble(&c, &params(5000, 43))
        .unwrap()
        .write(&other)
        .unwrap();
    let read = |p: &std::path::Path| std::fs::read(p).unwrap();
    assert_eq!(read(&a), read(&b));
    assert_ne!(read(&a), read(&other));
}

#[test]
fn every_sample_is_inside_the_joint_limits_and_matches_fk() {
    let c = chain("icub", "both_arms_torso");
    let d = babble(&c, &params(3000, 1)).unwrap();
    assert_eq!(d.len(), 3000);
    let limits = c.limits();
    let mut ws = c.workspace();
    let mut x = vec![0.0; c.n_outputs()];
    for i in 0..d.len() {
        let q = d.joints_of(i);
        for (v, l) in q.iter().zip(&limits) {
            assert!(l.contains(*v));
        }
        c.positions(&mut ws, q, &mut x).unwrap();
        assert_eq!(&x[..], d.positions_of(i));
    }
    // The samples cover the range: every joint gets near both of its limits.
    for (k, l) in limits.iter().enumerate() {
        let vals = (0..d.len()).map(|i| d.joints_of(i)[k]);
        let (lo, hi) = vals.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
        assert!(lo < l.min + 0.01 * l.span() && hi > l.max - 0.01 * l.span());
    }
}

#[test]
fn with_a_workspace_box_every_point_lies_in_the_box() {
    let c = chain("icub", "right_arm_torso")
        .with_points(&["r_palm"])
        .unwrap();
    // 275 x 200 x 120 mm in front of the right shoulder (x backward, so in front is x < 0).
    let b = Aabb::new([-0.375, 0.0, -0.06], [-0.10, 0.20, 0.06]).unwrap();
    let d = babble(
        &c,
        &BabbleParams {
            workspace: Some(b),
            ..params(2000, 3)
        },
    )
    .unwrap();
    assert_eq!(d.len(), 2000);
    assert!(d.meta.draws.unwrap() > 2000);
    for i in 0..d.len() {
        assert!(b.contains(d.positions_of(i)));
    }
}

#[test]
fn an_unreachable_box_is_an_error_not_a_hang() {
    let c = chain("icub", "right_arm").with_points(&["r_palm"]).unwrap();
    let far = Aabb::new([5.0, 5.0, 5.0], [6.0, 6.0, 6.0]).unwrap();
    let e = babble(
        &c,
        &BabbleParams {
            workspace: Some(far),
            max_draws_per_sample: 10,
            ranges: None,
            ..params(100, 1)
        },
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("workspace box") && e.contains("reachable"),
        "{e}"
    );
    // With the default budget (10,000 draws a sample, 20 million for 2,000 samples), a box no
    // draw reaches gives up after a million draws, naming the points that must reach it.
    let e = babble(
        &c,
        &BabbleParams {
            workspace: Some(far),
            ranges: None,
            ..params(2000, 1)
        },
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("only 0 of 1000000 ") && e.contains("(r_palm)"),
        "{e}"
    );
    assert!(Aabb::new([0.0, 0.0, 0.0], [1.0, f64::NAN, 1.0]).is_err());
    assert!(Aabb::new([0.0, 0.0, 0.0], [1.0, -1.0, 1.0]).is_err());
}

#[test]
fn sensor_noise_has_the_requested_standard_deviation() {
    let c = chain("staubli-tx90l", "arm").with_points(&["tcp"]).unwrap();
    let clean = babble(&c, &params(20_000, 9)).unwrap();
    let noisy = babble(
        &c,
        &BabbleParams {
            noise_mm: 2.0,
            ..params(20_000, 9)
        },
    )
    .unwrap();
    // Same postures (the noise is drawn after the posture), different positions.
    assert!(clean.q == noisy.q);
    let diffs: Vec<f64> = clean
        .x
        .iter()
        .zip(&noisy.x)
        .map(|(a, b)| (b - a) * 1e3)
        .collect();
    let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
    let sd = (diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / diffs.len() as f64).sqrt();
    assert!(
        mean.abs() < 0.05 && (sd - 2.0).abs() < 0.05,
        "mean {mean}, sd {sd}"
    );
    assert!(
        babble(
            &c,
            &BabbleParams {
                noise_mm: -1.0,
                ..params(10, 1)
            }
        )
        .is_err()
    );
}

#[test]
fn a_written_dataset_reads_back_exactly_with_or_without_its_sidecar() {
    let c = chain("icub", "both_arms_torso");
    let d = babble(&c, &params(500, 5)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("d.csv");
    d.write(&p).unwrap();
    let back = Dataset::read(&p).unwrap();
    assert_eq!(back, d);
    std::fs::remove_file(bodyschema::babble::sidecar(&p)).unwrap();
    let bare = Dataset::read(&p).unwrap();
    assert_eq!(bare.q, d.q);
    assert_eq!(bare.x, d.x);
    assert_eq!(bare.meta.joints, d.meta.joints);
    assert_eq!(bare.meta.points, d.meta.points);
}

#[test]
fn a_truncated_or_corrupt_dataset_is_an_error_naming_the_line() {
    let c = chain("icub", "right_arm_torso");
    let d = babble(&c, &params(50, 5)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("d.csv");
    d.write(&p).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    // Cut mid-row: line 51 has too few values.
    std::fs::write(&p, &text[..text.len() - 30]).unwrap();
    let e = Dataset::read(&p).unwrap_err().to_string();
    assert!(e.contains("line 51") && e.contains("columns"), "{e}");
    // Whole rows missing: the sidecar's count disagrees.
    let rows: Vec<&str> = text.lines().take(40).collect();
    std::fs::write(&p, rows.join("\n")).unwrap();
    let e = Dataset::read(&p).unwrap_err().to_string();
    assert!(e.contains("truncated"), "{e}");
    let mut bad: Vec<String> = text.lines().map(String::from).collect();
    bad[3] = bad[3].replacen(',', ",abc,", 1);
    std::fs::write(&p, bad.join("\n")).unwrap();
    let e = Dataset::read(&p).unwrap_err().to_string();
    assert!(
        e.contains("line 4") && e.contains("'abc' is not a number"),
        "{e}"
    );
}

#[test]
fn babbling_in_joint_ranges_keeps_every_joint_inside_them() {
    let chain = common::chain("staubli-tx90l", "arm");
    let ranges =
        bodyschema::babble::parse_ranges_deg("-60:60,full,full,-90:90,full,0:0", &chain).unwrap();
    let data = babble(
        &chain,
        &BabbleParams {
            samples: 500,
            seed: 3,
            ranges: Some(ranges.clone()),
            ..BabbleParams::default()
        },
    )
    .unwrap();
    for i in 0..data.len() {
        for (v, r) in data.joints_of(i).iter().zip(&ranges) {
            assert!(*v >= r.min && *v <= r.max);
        }
        assert_eq!(data.joints_of(i)[5], 0.0);
    }
    assert_eq!(data.meta.joint_ranges.as_ref(), Some(&ranges));
    for bad in [
        "-60:60",
        "-60:60,full,full,-90:90,full,zero",
        "-200:60,full,full,full,full,full",
    ] {
        let e = bodyschema::babble::parse_ranges_deg(bad, &chain)
            .and_then(|r| {
                babble(
                    &chain,
                    &BabbleParams {
                        samples: 10,
                        ranges: Some(r),
                        ..BabbleParams::default()
                    },
                )
            })
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("j1") || e.contains("j6") || e.contains("joints"),
            "{e}"
        );
    }
}

/// A sidecar is checked before its data are used: its format, units, noise, joint ranges and box
/// (which say where a schema learnt from the data is trusted), and that its joints and points
/// name the CSV's columns in order. Each error names the sidecar and the field.
#[test]
fn a_sidecar_that_does_not_describe_its_data_is_refused_by_field() {
    let c = chain("staubli-tx90l", "arm");
    let ranges =
        bodyschema::babble::parse_ranges_deg("-60:60,full,full,full,full,full", &c).unwrap();
    let d = babble(
        &c,
        &BabbleParams {
            ranges: Some(ranges),
            ..params(20, 3)
        },
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("d.csv");
    d.write(&p).unwrap();
    let side = bodyschema::babble::sidecar(&p);
    let original = std::fs::read_to_string(&side).unwrap();
    let good: serde_json::Value = serde_json::from_str(&original).unwrap();
    let refused = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v = good.clone();
        edit(&mut v);
        std::fs::write(&side, v.to_string()).unwrap();
        let e = Dataset::read(&p).unwrap_err().to_string();
        assert!(e.contains("d.csv.json") || e.contains("d.csv"), "{e}");
        e
    };
    let e = refused(&|v| v["format"] = "bodyschema-babble/9".into());
    assert!(e.contains("format"), "{e}");
    let e = refused(&|v| v["position_unit"] = "mm".into());
    assert!(e.contains("position_unit: 'mm'"), "{e}");
    let e = refused(&|v| v["joint_units"][2] = "deg".into());
    assert!(e.contains("joint_units[2]: 'deg'"), "{e}");
    let e = refused(&|v| v["joint_ranges"][0]["min"] = 2.0.into());
    assert!(e.contains("joint_ranges[0]"), "{e}");
    let e = refused(&|v| v["noise_mm"] = (-1.0).into());
    assert!(e.contains("noise_mm"), "{e}");
    let e = refused(&|v| v["joints"][1] = "j9".into());
    assert!(e.contains("column 2 is 'j2'") && e.contains("'j9'"), "{e}");
    // Read back exactly, the ranges' last bits included (serde_json's float_roundtrip).
    std::fs::write(&side, original).unwrap();
    assert_eq!(Dataset::read(&p).unwrap(), d);
}
