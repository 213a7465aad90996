//! Learning the body as it really is: from what a camera sees, robustly, and online.

use bodyschema::babble::{BabbleParams, babble};
use bodyschema::observe::{
    babble_seen, camera::Camera, evaluate, evaluate_nominal, real_body::RealBody, track,
};
use bodyschema::schema::SchemaMap;
use bodyschema::schema::adapt::{AdaptParams, ChainAdapter};
use bodyschema::schema::fit::chain_schema_of;
use std::path::Path;

const BODY: &str = crate::common::TX90L_REAL;

fn camera(outliers: f64) -> Camera {
    Camera::parse(
        &format!(
            "seed = 2\nangle_deg = 2.0\ndistance_mm = 20.0\nnoise_mm = 2.0\noutliers = {outliers}\n"
        ),
        "camera.toml",
    )
    .unwrap()
}

fn body() -> RealBody {
    RealBody::parse(BODY, Path::new("body.toml")).unwrap()
}

fn fit(data: &bodyschema::babble::Dataset, body: &RealBody) -> bodyschema::schema::Schema {
    chain_schema_of(data, Some(&body.nominal)).unwrap()
}

#[test]
fn a_schema_learns_the_real_body_and_the_camera_where_the_description_misses() {
    let b = body();
    let cam = camera(0.0);
    let seen = babble_seen(&b, &cam, 600, 1, None).unwrap();
    let schema = fit(&seen.data, &b);
    let learnt = evaluate(&schema, &b, &cam, 2000, 9).unwrap();
    let nominal = evaluate_nominal(&b, &cam, 2000, 9).unwrap();
    assert!(learnt.rmse_mm < 0.6, "learnt {} mm", learnt.rmse_mm);
    assert!(
        nominal.rmse_mm > 20.0,
        "the description {} mm",
        nominal.rmse_mm
    );
}

#[test]
fn outliers_do_not_move_a_fitted_schema_beyond_a_bound() {
    let b = body();
    let clean = babble_seen(&b, &camera(0.0), 600, 1, None).unwrap();
    // The same readings and noise, 5 % of them replaced by detections up to 2 m off.
    let wild = babble_seen(&b, &camera(0.05), 600, 1, None).unwrap();
    assert!(wild.outlier.iter().filter(|o| **o).count() > 15);
    let a = fit(&clean.data, &b);
    let w = fit(&wild.data, &b);
    let (ea, ew) = (
        evaluate(&a, &b, &camera(0.0), 2000, 9).unwrap().rmse_mm,
        evaluate(&w, &b, &camera(0.0), 2000, 9).unwrap().rmse_mm,
    );
    assert!(ew < ea + 0.3, "with outliers {ew} mm, without {ea} mm");
}

fn adapter(b: &RealBody, outliers: f64) -> (ChainAdapter, Vec<f64>) {
    let seen = babble_seen(b, &camera(outliers), 600, 1, None).unwrap();
    let SchemaMap::Chain(c) = fit(&seen.data, b).map else {
        panic!("a chain schema")
    };
    let check = babble(
        &b.nominal,
        &BabbleParams {
            samples: 200,
            seed: 77,
            ..BabbleParams::default()
        },
    )
    .unwrap();
    (
        ChainAdapter::after_fit(c, AdaptParams::default(), &seen.data.q, &seen.data.x).unwrap(),
        check.q,
    )
}

#[test]
fn adaptation_recovers_a_grasped_tool_and_keeps_the_rest() {
    let b = body();
    let (mut ad, check) = adapter(&b, 0.01);
    let mut held = b.clone();
    held.grasp([0.0, 0.0, 150.0]).unwrap();
    let t = track(&mut ad, &held, &camera(0.01), 120, 5, &check).unwrap();
    assert!(t.error_mm[0] > 100.0, "{}", t.error_mm[0]);
    // Back under 1 mm within 50 observations, over the whole joint range.
    assert!(t.error_mm[50] < 1.0, "after 50: {} mm", t.error_mm[50]);
    assert!(t.steps.iter().any(|s| s.change));
    assert!(t.update_us < 1000.0, "{} µs per update", t.update_us);
}

#[test]
fn a_wild_observation_is_rejected_and_moves_nothing() {
    let b = body();
    let (mut ad, check) = adapter(&b, 0.0);
    let before = ad.schema().clone();
    let q = &check[..6];
    let mut ws = b.workspace();
    let mut x = [0.0; 3];
    b.positions(&mut ws, q, &mut x).unwrap();
    let wild = [x[0] + 1.2, x[1] - 0.8, x[2] + 0.5];
    let step = ad.observe(q, &wild).unwrap();
    assert!(!step.accepted && !step.change, "{step:?}");
    assert_eq!(ad.schema(), &before);
    assert!(
        ad.observe(&q[..5], &wild)
            .unwrap_err()
            .to_string()
            .contains("6 joint values")
    );
    assert!(
        ad.observe(q, &[f64::NAN, 0.0, 0.0])
            .unwrap_err()
            .to_string()
            .contains("not finite")
    );
}

#[test]
fn real_body_and_camera_files_name_the_field_at_fault() {
    let e = |t: &str| {
        RealBody::parse(t, Path::new("b.toml"))
            .unwrap_err()
            .to_string()
    };
    let m = e("robot = \"staubli-tx90l\"\n[deviations]\nzero_offset_deg = [1, 2]\n");
    assert!(
        m.contains("b.toml") && m.contains("zero_offset_deg") && m.contains("6 joints"),
        "{m}"
    );
    let m = e("robot = \"staubli-tx90l\"\n[deviations]\norigin_sigma_mm = -1\n");
    assert!(m.contains("origin_sigma_mm"), "{m}");
    let m = e("robot = \"staubli-tx90l\"\ncolour = 3\n");
    assert!(m.contains("colour"), "{m}");
    let m = e("seed = 1\n");
    assert!(m.contains("robot") && m.contains("urdf"), "{m}");
    let c = |t: &str| Camera::parse(t, "c.toml").unwrap_err().to_string();
    assert!(c("outliers = 1.5\n").contains("outliers"));
    assert!(c("angle_deg = 2\nrotation_deg = [1, 0, 0]\n").contains("angle_deg"));
    assert!(c("noise_mm = nan\n").contains("noise_mm"));
}

#[test]
fn an_unchanged_body_raises_no_change_and_stays_where_it_was() {
    let b = body();
    let (mut ad, check) = adapter(&b, 0.01);
    let t = track(&mut ad, &b, &camera(0.01), 400, 21, &check).unwrap();
    assert!(
        t.steps.iter().all(|s| !s.change),
        "a change was raised on an unchanged body"
    );
    let end = *t.error_mm.last().unwrap();
    assert!(end < t.error_mm[0] + 0.2, "{} -> {end} mm", t.error_mm[0]);
}

#[test]
fn a_hybrid_schema_learns_the_sag_no_rigid_chain_explains() {
    use bodyschema::schema::fit::hybrid_schema_of;
    use bodyschema::schema::train::TrainParams;
    let text = format!("{BODY}\n[sag]\nmm_per_m = 10.0\n");
    let b = RealBody::parse(&text, Path::new("sag.toml")).unwrap();
    let seen = babble_seen(&b, &Camera::perfect(), 1500, 3, None).unwrap();
    let chain = fit(&seen.data, &b);
    let params = TrainParams {
        lm_epochs: 30,
        time_limit_s: Some(20.0),
        ..TrainParams::default()
    };
    let mut quiet = |_: &bodyschema::schema::Network,
                     _: &bodyschema::schema::train::TrainState|
     -> bodyschema::Result<bool> { Ok(true) };
    let hybrid =
        hybrid_schema_of(&seen.data, Some(&b.nominal), &[12], &params, &mut quiet).unwrap();
    let perfect = Camera::perfect();
    let ec = evaluate(&chain, &b, &perfect, 2000, 9).unwrap().rmse_mm;
    let eh = evaluate(&hybrid, &b, &perfect, 2000, 9).unwrap().rmse_mm;
    assert!(eh < 0.6 * ec, "hybrid {eh} mm, chain alone {ec} mm");
    // It saves and loads as its own kind, and PMP's map of it equals its prediction.
    let back =
        bodyschema::schema::Schema::from_bytes(&hybrid.to_bytes(&[], &[]).unwrap(), "h").unwrap();
    assert_eq!(back.map, hybrid.map);
    assert!(back.mlp().unwrap_err().to_string().contains("hybrid"));
    let map = bodyschema::pmp::LearntMap::from_schema(&hybrid).unwrap();
    let body = bodyschema::pmp::BodyMap::Learnt(map);
    let mut ws = body.workspace();
    let q = seen.data.joints_of(0);
    let mut x = vec![0.0; 3];
    let jac = body.eval(&mut ws, q, &mut x).unwrap().clone();
    let pred = bodyschema::schema::eval::predict(&hybrid, q);
    for k in 0..3 {
        assert!(
            (x[k] - pred[k] * 1e3).abs() < 1e-6,
            "{} vs {}",
            x[k],
            pred[k] * 1e3
        );
    }
    let fd = |i: usize| {
        let (mut qp, mut qm) = (q.to_vec(), q.to_vec());
        qp[i] += 1e-6;
        qm[i] -= 1e-6;
        let (p, m) = (
            bodyschema::schema::eval::predict(&hybrid, &qp),
            bodyschema::schema::eval::predict(&hybrid, &qm),
        );
        [0, 1, 2].map(|k| (p[k] - m[k]) / 2e-6 * 1e3)
    };
    for i in 0..q.len() {
        let d = fd(i);
        for k in 0..3 {
            assert!(
                (jac[(k, i)] - d[k]).abs() < 1e-4 * (1.0 + d[k].abs()),
                "J[{k},{i}]"
            );
        }
    }
}

#[test]
fn the_true_model_is_the_real_body_with_its_offsets_folded_in() {
    let mut b = body();
    b.grasp([0.0, 30.0, 60.0]).unwrap();
    b.slip(2, 1.5).unwrap();
    let model = b.true_model().unwrap();
    let pts: Vec<&str> = b.truth.point_names().collect();
    let joints: Vec<&str> = b.truth.joint_names().collect();
    let c = bodyschema::kinematics::Chain::new(model, b.truth.name(), &joints, &pts).unwrap();
    let check = babble(
        &b.nominal,
        &BabbleParams {
            samples: 50,
            seed: 3,
            ..BabbleParams::default()
        },
    )
    .unwrap();
    let (mut ws, mut cws) = (b.workspace(), c.workspace());
    let (mut x, mut y) = ([0.0; 3], [0.0; 3]);
    for q in check.q.chunks_exact(b.nominal.dof()) {
        b.positions(&mut ws, q, &mut x).unwrap();
        c.positions(&mut cws, q, &mut y).unwrap();
        assert!(
            (0..3).all(|k| (x[k] - y[k]).abs() < 1e-12),
            "{x:?} vs {y:?}"
        );
    }
}

#[test]
fn an_eye_of_a_camera_sees_where_the_camera_does() {
    let cam = camera(0.0).clean();
    let mut eye = bodyschema::tasks::perception::Eye::of_camera(&cam, 1).unwrap();
    for p in [[0.3, -0.2, 0.5], [-0.4, 0.1, 0.0]] {
        let seen = eye.see(p.map(|v| v * 1e3));
        let want = cam.ideal(&p);
        assert!((0..3).all(|k| (seen[k] - want[k] * 1e3).abs() < 1e-9));
    }
}

#[test]
fn reaching_through_a_grasp_a_followed_schema_recovers_where_a_kept_one_misses() {
    use bodyschema::tasks::on_real_body::{Change, Knower, MidRun, reach_run};
    let b = body();
    let cam = camera(0.01);
    let seen = babble_seen(&b, &cam, 600, 1, None).unwrap();
    let schema = fit(&seen.data, &b);
    let SchemaMap::Chain(c) = schema.map.clone() else {
        panic!("a chain schema")
    };
    let ad =
        ChainAdapter::after_fit(c, AdaptParams::default(), &seen.data.q, &seen.data.x).unwrap();
    let grasp = MidRun {
        at: 20,
        change: Change::Grasp([0.0, 0.0, 150.0]),
    };
    let mut kept = Knower::Learnt(Box::new(schema.clone()));
    let mut followed = Knower::adapted(schema, ad).unwrap();
    let k = reach_run(&b, &cam, &mut kept, 80, Some(&grasp), 5).unwrap();
    let f = reach_run(&b, &cam, &mut followed, 80, Some(&grasp), 5).unwrap();
    let rms = |e: &[f64]| (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
    // Before the grasp both reach the seen targets; after it only the followed one does.
    assert!(rms(&k[..20]) < 1.5 && rms(&f[..20]) < 1.5);
    assert!(rms(&k[60..]) > 50.0, "kept: {} mm", rms(&k[60..]));
    assert!(rms(&f[60..]) < 2.0, "followed: {} mm", rms(&f[60..]));
}

#[test]
fn the_pusher_sees_through_the_camera_in_its_own_base_frame() {
    let cam = camera(0.0).clean();
    let scene = bodyschema::tasks::scene::Scene::builtin("staubli-fuse-box").unwrap();
    let p = scene.pusher.clone().unwrap();
    let cp = bodyschema::tasks::on_real_body::camera_of_pusher(&cam, &scene).unwrap();
    let b = nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(
            p.base_mm[0] * 1e-3,
            p.base_mm[1] * 1e-3,
            p.base_mm[2] * 1e-3,
        ),
        nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Vector3::z_axis(),
            p.yaw_deg.to_radians(),
        ),
    );
    // A point of the pusher's, in its base frame: seen in the world, then taken to the base.
    let local = nalgebra::Point3::new(0.4, -0.1, 0.6);
    let w = cam.ideal((b * local).coords.as_slice());
    let back = b.inverse() * nalgebra::Point3::new(w[0], w[1], w[2]);
    let direct = cp.ideal(local.coords.as_slice());
    assert!((0..3).all(|k| (back[k] - direct[k]).abs() < 1e-12));
}

#[test]
fn a_small_bend_is_weighed_from_before_it_was_noticed() {
    // The evidence that builds up before a small change is detected is replayed, so most
    // streams are back under 1 mm within 50 observations, and none goes astray.
    let b = body();
    let (ad, check) = adapter(&b, 0.01);
    let mut bent = b.clone();
    bent.bend(3, [0.0, 1.0, 0.0], 3.0).unwrap();
    let mut at_50 = Vec::new();
    for seed in 0..6 {
        let t = track(&mut ad.clone(), &bent, &camera(0.01), 60, 30 + seed, &check).unwrap();
        assert!(t.error_mm[0] > 2.0, "the bend shows: {} mm", t.error_mm[0]);
        at_50.push(t.error_mm[50]);
    }
    let under = at_50.iter().filter(|e| **e < 1.0).count();
    assert!(under >= 5, "after 50 observations: {at_50:?} mm");
    assert!(at_50.iter().all(|e| *e < 3.0), "{at_50:?} mm");
}

#[test]
fn a_second_change_while_the_first_is_weighed_is_taken() {
    let b = body();
    let (ad, check) = adapter(&b, 0.01);
    let mut slipped = b.clone();
    slipped.slip(1, 2.0).unwrap();
    let mut both = slipped.clone();
    both.grasp([0.0, 0.0, 150.0]).unwrap();
    for seed in [40, 42, 44] {
        let mut ad = ad.clone();
        let first = track(&mut ad, &slipped, &camera(0.01), 10, seed, &check).unwrap();
        assert!(first.steps.iter().any(|s| s.change));
        // The tool is grasped while the slip is still being weighed.
        let t = track(&mut ad, &both, &camera(0.01), 250, seed + 1, &check).unwrap();
        assert!(t.error_mm[0] > 100.0, "{}", t.error_mm[0]);
        assert!(t.steps.iter().any(|s| s.change));
        // Taken, though what the slip's weighing left unlearnt stays (about 1-1.5 mm).
        let end = t.error_mm[249];
        assert!(end < 2.5, "after 250: {end} mm");
    }
}

/// A sliding joint's zero offset is a length (`zero_offset_mm`), a turning joint's an angle:
/// either given in the other's unit is refused naming the joint, and a slid offset moves the
/// true point as the reading plus the offset does.
#[test]
fn a_sliding_joints_offset_is_in_mm_and_units_are_not_mixed() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("slider.urdf"),
        r#"<robot name="slider">
  <link name="base"/><link name="a"/><link name="b"/><link name="tip"/>
  <joint name="turn" type="revolute"><parent link="base"/><child link="a"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="slide" type="prismatic"><parent link="a"/><child link="b"/>
    <origin xyz="0.2 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.3" effort="1" velocity="0.5"/></joint>
  <joint name="end" type="fixed"><parent link="b"/><child link="tip"/>
    <origin xyz="0.05 0 0"/></joint>
</robot>"#,
    )
    .unwrap();
    let toml = dir.path().join("real.toml");
    let head = "urdf = \"slider.urdf\"\nbase = \"base\"\ntip = \"tip\"\n[deviations]\n";
    let err = |dev: &str| {
        RealBody::parse(&format!("{head}{dev}\n"), &toml)
            .unwrap_err()
            .to_string()
    };
    let m = err("zero_offset_deg = [0, 1]");
    assert!(m.contains("'slide'") && m.contains("zero_offset_mm"), "{m}");
    let m = err("zero_offset_mm = [2, 0]");
    assert!(m.contains("'turn'") && m.contains("zero_offset_deg"), "{m}");
    let m = err("zero_offset_mm = [0, nan]");
    assert!(m.contains("zero_offset_mm"), "{m}");

    let mut real = RealBody::parse(&format!("{head}zero_offset_mm = [0, 5]\n"), &toml).unwrap();
    let plain = RealBody::parse(head, &toml).unwrap();
    let (mut w, mut w0) = (real.workspace(), plain.workspace());
    let (mut x, mut x0) = ([0.0; 3], [0.0; 3]);
    for q in [[0.0, 0.1], [0.7, 0.25], [-1.2, 0.0]] {
        real.positions(&mut w, &q, &mut x).unwrap();
        plain
            .positions(&mut w0, &[q[0], q[1] + 0.005], &mut x0)
            .unwrap();
        let d = (0..3).map(|k| (x[k] - x0[k]).powi(2)).sum::<f64>().sqrt();
        assert!(d < 1e-12, "{d} m at {q:?}");
    }
    let m = real.slip(1, 2.0).unwrap_err().to_string();
    assert!(m.contains("'slide'"), "{m}");
    real.slip(0, 2.0).unwrap();
    let m = real.bend(0, [0.0; 3], 1.0).unwrap_err().to_string();
    assert!(m.contains("axis"), "{m}");
}

/// The `adapt --errors` CSV names a kept change in words, not in Rust's debug form.
#[test]
fn a_kept_change_is_named_in_words() {
    use bodyschema::schema::adapt::ChangedPart;
    assert_eq!(ChangedPart::Beyond(3).to_string(), "beyond_joint_3");
    assert_eq!(ChangedPart::Tool.to_string(), "tool");
}

/// A truth sidecar (`<file>.truth.csv`) holds finite numbers and 0/1 outlier flags; anything
/// else is refused naming the file and the line, never read as NaN or as "not an outlier".
#[test]
fn a_truth_sidecar_with_nan_or_a_bad_flag_is_refused_naming_the_line() {
    use bodyschema::observe::{Observed, truth_sidecar};
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("seen.csv");
    let side = truth_sidecar(&p);
    std::fs::write(
        &side,
        "tcp_x_true,tcp_y_true,tcp_z_true,outlier\n0.1,0.2,0.3,0\n0.4,0.5,0.6,1\n",
    )
    .unwrap();
    let (truth, outlier) = Observed::read_truth(&p, 1).unwrap();
    assert_eq!(truth, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
    assert_eq!(outlier, [false, true]);
    std::fs::write(&side, "h\n0.1,NaN,0.3,0\n").unwrap();
    let e = Observed::read_truth(&p, 1).unwrap_err().to_string();
    assert!(
        e.contains("line 2") && e.contains("'NaN' is not a finite number"),
        "{e}"
    );
    std::fs::write(&side, "h\n0.1,0.2,0.3,yes\n").unwrap();
    let e = Observed::read_truth(&p, 1).unwrap_err().to_string();
    assert!(e.contains("line 2") && e.contains("outlier 'yes'"), "{e}");
}

/// `may_change` is a promise: no observation is taken as a change when it said none could be.
/// Checked over a grasp, a slipped-looking shift, wild detections and quiet stretches.
#[test]
fn no_change_comes_when_the_adapter_said_none_could() {
    let b = body();
    let (mut ad, _) = adapter(&b, 0.0);
    let mut held = b.clone();
    held.grasp([0.0, 20.0, 80.0]).unwrap();
    let (mut quiet, mut changes) = (0, 0);
    for (k, body) in [&b, &held, &b].into_iter().enumerate() {
        let seen = babble_seen(body, &camera(0.03), 150, 40 + k as u64, None).unwrap();
        for i in 0..seen.data.len() {
            let possible = ad.may_change();
            let step = ad
                .observe(seen.data.joints_of(i), seen.data.positions_of(i))
                .unwrap();
            assert!(
                possible || !step.change,
                "observation {i} of stretch {k}: {step:?}"
            );
            quiet += usize::from(!possible);
            changes += usize::from(step.change);
        }
    }
    // Both sides of the promise were exercised.
    assert!(
        changes >= 2 && quiet > 100,
        "{changes} changes, {quiet} quiet steps"
    );
}

/// Each sighting may come with its own covariance (a depth camera errs more along its ray): the
/// same noise on every axis gives the same follower as `observe`; a sighting whose x is stated
/// as a metre uncertain moves the schema's x there by almost nothing while its y and z count in
/// full; covariances that are not symmetric and positive definite, or of the wrong size, are
/// refused by name.
#[test]
fn a_sightings_own_covariance_weighs_each_axis_by_what_it_tells() {
    let b = body();
    let (start, check) = adapter(&b, 0.0);
    let r = (2e-3f64).powi(2);
    let iso = [r, 0.0, 0.0, 0.0, r, 0.0, 0.0, 0.0, r];
    let (mut plain, mut stated) = (start.clone(), start.clone());
    let mut ws = b.workspace();
    let mut x = [0.0; 3];
    for q in check.chunks_exact(6).take(20) {
        b.positions(&mut ws, q, &mut x).unwrap();
        let seen = [x[0] + 1e-3, x[1] - 1e-3, x[2] + 2e-3];
        let (p, s) = (
            plain.observe(q, &seen).unwrap(),
            stated.observe_with_noise(q, &seen, &iso).unwrap(),
        );
        assert_eq!(p.accepted, s.accepted);
        assert!((p.sigmas - s.sigmas).abs() < 1e-9, "{p:?} against {s:?}");
    }
    let (a, c) = (plain.schema().params(), stated.schema().params());
    let apart = crate::common::largest_difference(&a, &c);
    assert!(
        apart < 1e-12,
        "the same noise, stated or not, {apart} m apart"
    );

    // 5 mm off along y, and along x or not: with x stated a metre uncertain, what x says
    // makes no difference; stated 2 mm uncertain, it does.
    let q = &check[..6];
    let predict = |f: &ChainAdapter| {
        let mut out = [0.0; 3];
        f.schema().forward(&mut f.schema().workspace(), q, &mut out);
        out
    };
    let before = predict(&start);
    let loose_x = [1.0, 0.0, 0.0, 0.0, r, 0.0, 0.0, 0.0, r];
    let after = |off_x: f64, noise: &[f64]| {
        let mut f = start.clone();
        let seen = [before[0] + off_x, before[1] + 5e-3, before[2]];
        f.observe_with_noise(q, &seen, noise).unwrap();
        predict(&f)
    };
    let x_says = |noise: &[f64]| {
        let (a, b) = (after(5e-3, noise), after(0.0, noise));
        (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max)
    };
    let (loose, tight) = (x_says(&loose_x), x_says(&iso));
    assert!(
        loose < 1e-4 * tight && tight > 1e-5,
        "x moved the schema {loose} m loose, {tight} m tight"
    );
    let dy = after(0.0, &loose_x)[1] - before[1];
    assert!(dy > 1e-5, "y moved {dy} m");
    let seen = [before[0], before[1] + 5e-3, before[2]];

    let mut f = start.clone();
    for (bad, why) in [
        (vec![r; 8], "9 values"),
        (
            [r, 1e-6, 0.0, 0.0, r, 0.0, 0.0, 0.0, r].to_vec(),
            "symmetric",
        ),
        (
            [r, 0.0, 0.0, 0.0, -r, 0.0, 0.0, 0.0, r].to_vec(),
            "positive definite",
        ),
        (
            [f64::NAN, 0.0, 0.0, 0.0, r, 0.0, 0.0, 0.0, r].to_vec(),
            "point 0",
        ),
    ] {
        let e = f
            .observe_with_noise(q, &seen, &bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("noise") && e.contains(why), "{e}");
    }
}
