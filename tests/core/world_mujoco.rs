//! The MuJoCo world (feature `mujoco`): rendered frames and the detector against MuJoCo's own
//! marker positions, occlusion, servo sag against the schema's prediction, a schema learnt from
//! pixels, and the errors that pass on MuJoCo's messages.

use std::path::Path;

use bodyschema::schema::eval::{ErrorStats, predict};
use bodyschema::world::detect::PALETTE;
use bodyschema::world::file::WorldSetup;
use bodyschema::world::mujoco::{MujocoSpec, MujocoWorld, projected_marker};
use bodyschema::world::{Referee, Settle, World, babble, move_to};

fn ur5() -> WorldSetup {
    WorldSetup::load(Path::new("examples/worlds/ur5.toml")).unwrap()
}

fn small(mut s: WorldSetup) -> WorldSetup {
    s.scene.camera.width = 320;
    s.scene.camera.height = 240;
    s
}

#[test]
fn the_detector_finds_every_visible_marker_within_half_a_pixel_of_mujocos() {
    let s = ur5();
    let mut world = s.mujoco().unwrap();
    let nominal = s.body.nominal.clone();
    let postures = bodyschema::babble::babble(
        &nominal,
        &bodyschema::babble::BabbleParams {
            samples: 12,
            seed: 4,
            ..Default::default()
        },
    )
    .unwrap();
    let mut q = vec![0.0; nominal.dof()];
    let (mut seen, mut worst) = (0, 0.0f64);
    for target in postures.q.chunks_exact(nominal.dof()) {
        move_to(&mut world, target, &Settle::default(), &mut q).unwrap();
        world.look().unwrap();
        for (k, d) in world.detections().to_vec().into_iter().enumerate() {
            let (Some(d), Some(truth)) = (d, projected_marker(&mut world, k)) else {
                continue;
            };
            let miss = ((d.uv[0] - truth[0]).powi(2) + (d.uv[1] - truth[1]).powi(2)).sqrt();
            worst = worst.max(miss);
            seen += 1;
        }
    }
    assert!(seen >= 8, "only {seen} markers seen in 12 frames");
    assert!(worst < 0.5, "a marker found {worst} px from its projection");
}

/// A one-joint arm with a marker, a camera, and a wall that hides the marker at some angles.
const WALLED: &str = r#"
<mujoco>
  <visual><global offwidth="320" offheight="240"/></visual>
  <asset><material name="m0" rgba="1 0 0 1" emission="1" specular="0" shininess="0"/></asset>
  <worldbody>
    <camera name="eye" pos="1.5 0 0.5" xyaxes="0 1 0 0 0 1" fovy="50"/>
    <geom name="wall" type="box" pos="0.9 0.35 0.5" size="0.02 0.2 0.3" rgba="0.5 0.5 0.5 1"/>
    <body name="link" pos="0 0 0.5">
      <joint name="j" type="hinge" axis="0 0 1" damping="1"/>
      <geom type="capsule" fromto="0 0 0 0.35 0 0" size="0.03"/>
      <geom name="marker:tip" type="sphere" pos="0.42 0 0" size="0.02" material="m0" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator><position joint="j" kp="200" kv="5"/></actuator>
</mujoco>"#;

fn walled_spec() -> MujocoSpec {
    MujocoSpec {
        source: "walled".into(),
        joints: vec!["j".into()],
        markers: vec!["tip".into()],
        camera: "eye".into(),
        width: 320,
        height: 240,
        stated_camera: nalgebra::Isometry3::identity(),
        encoder_offset: vec![0.0],
        start: vec![0.0],
        detect: Default::default(),
        depth_noise: 0.0,
        depth_seed: 0,
        parts: None,
        pusher: None,
    }
}

#[test]
fn a_hidden_marker_gives_no_observation() {
    let mut world = MujocoWorld::from_xml_text(WALLED, walled_spec()).unwrap();
    let mut q = [0.0];
    move_to(&mut world, &[0.0], &Settle::default(), &mut q).unwrap();
    assert!(
        world.look().unwrap().markers[0].is_some(),
        "in the open it is seen"
    );
    // Turned 40° towards +y the marker is behind the wall.
    move_to(&mut world, &[0.7], &Settle::default(), &mut q).unwrap();
    assert!(
        world.look().unwrap().markers[0].is_none(),
        "behind the wall it is not"
    );
    // Turned away from the camera it is hidden by its own link.
    move_to(&mut world, &[3.0], &Settle::default(), &mut q).unwrap();
    let look = world.look().unwrap();
    assert!(
        look.markers[0].is_none(),
        "behind the link it is not: {look:?}"
    );
}

#[test]
fn a_posture_settles_where_the_description_predicts_within_the_servos_sag() {
    let s = small(ur5());
    let mut world = s.mujoco().unwrap();
    let truth = s.body.clone();
    let n = truth.nominal.dof();
    let mut ws = truth.workspace();
    let mut q = vec![0.0; n];
    let mut x_cmd = vec![0.0; 6];
    let mut x_read = vec![0.0; 6];
    let mut judged = vec![0.0; 6];
    let mut biggest_sag = 0.0f64;
    for (i, target) in [
        vec![0.0, -1.2, 1.0, -1.4, -1.5, 0.0],
        vec![0.5, -0.6, 0.4, -1.0, -1.2, 0.3],
        vec![-0.8, -1.8, 1.6, -0.5, -1.9, -0.4],
    ]
    .iter()
    .enumerate()
    {
        move_to(&mut world, target, &Settle::default(), &mut q).unwrap();
        let sag = q
            .iter()
            .zip(target)
            .fold(0.0f64, |a, (r, t)| a.max((r - t).abs()));
        biggest_sag = biggest_sag.max(sag);
        // The true body at the commanded posture, and at the one the encoders read.
        truth.positions(&mut ws, target, &mut x_cmd).unwrap();
        truth.positions(&mut ws, &q, &mut x_read).unwrap();
        world.true_markers(&mut judged).unwrap();
        let seen_as = |x: &[f64]| -> Vec<f64> {
            x.chunks_exact(3)
                .flat_map(|p| s.camera_error.ideal(p))
                .collect()
        };
        let err_cmd = ErrorStats::from_positions(&seen_as(&x_cmd), &judged).max_mm;
        let err_read = ErrorStats::from_positions(&seen_as(&x_read), &judged).max_mm;
        // The encoders tell where the body is: the description of the truth agrees to well
        // under a millimetre; the command alone is off by what the servos sag.
        assert!(
            err_read < 0.5,
            "posture {i}: {err_read} mm off at the encoders' reading"
        );
        let lever = 1.0; // m: no UR5 marker is farther than this from any joint axis
        assert!(
            err_cmd <= sag * lever * 1e3 * 1.5 + 0.5,
            "posture {i}: {err_cmd} mm off at the command, sag {sag} rad"
        );
    }
    assert!(
        biggest_sag > 1e-4,
        "servos with finite gains sag ({biggest_sag} rad)"
    );
}

#[test]
fn a_schema_learnt_from_pixels_beats_the_description() {
    let s = WorldSetup::load(Path::new("examples/worlds/panda-tool.toml")).unwrap();
    let mut world = s.mujoco().unwrap();
    let nominal = s.body.nominal.clone();
    let got = babble(
        &mut world,
        &nominal,
        120,
        1,
        None,
        &Settle::default(),
        &mut |_| true,
    )
    .unwrap();
    assert!(
        got.observed.data.len() >= 60,
        "{} complete looks of 120",
        got.observed.data.len()
    );
    let schema =
        bodyschema::schema::fit::chain_schema_of(&got.observed.data, Some(&nominal)).unwrap();
    let check = babble(
        &mut world,
        &nominal,
        40,
        77,
        None,
        &Settle::default(),
        &mut |_| true,
    )
    .unwrap();
    let pred = predict(&schema, &check.observed.data.q);
    let learnt = ErrorStats::from_positions(&pred, &check.observed.truth).rmse_mm;
    let believed =
        bodyschema::tasks::world_run::described_positions(&nominal, &check.observed.data.q)
            .unwrap();
    let described = ErrorStats::from_positions(&believed, &check.observed.truth).rmse_mm;
    assert!(
        described > 10.0 * learnt,
        "learnt {learnt} mm, description {described} mm"
    );
}

#[test]
fn errors_name_the_model_and_pass_on_mujocos_message() {
    let e = MujocoWorld::from_xml_text(
        "<mujoco><worldbody><geom type=\"sphere\"/></worldbody>",
        walled_spec(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("walled") && e.contains("MuJoCo refused"), "{e}");
    let mut spec = walled_spec();
    spec.camera = "nose".into();
    let e = MujocoWorld::from_xml_text(WALLED, spec)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no camera 'nose'"), "{e}");
    let mut spec = walled_spec();
    spec.markers = vec!["elbow".into()];
    let e = MujocoWorld::from_xml_text(WALLED, spec)
        .unwrap_err()
        .to_string();
    assert!(e.contains("marker geom 'marker:elbow'"), "{e}");
    let mut spec = walled_spec();
    spec.joints = vec!["knee".into()];
    let e = MujocoWorld::from_xml_text(WALLED, spec)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no joint 'knee'"), "{e}");
    let e = MujocoWorld::from_file(Path::new("/nonexistent/cell.xml"), walled_spec())
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/cell.xml"), "{e}");
    assert_eq!(PALETTE[0], [255, 0, 0]);
}

#[test]
fn a_welded_tool_is_followed_from_the_camera() {
    use bodyschema::schema::SchemaMap;
    use bodyschema::schema::adapt::{AdaptParams, ChainAdapter};
    let mut s = WorldSetup::load(Path::new("examples/worlds/icub-arm-torso.toml")).unwrap();
    let mut world = s.mujoco().unwrap();
    let nominal = s.body.nominal.clone();
    let settle = Settle::default();
    let got = babble(&mut world, &nominal, 100, 1, None, &settle, &mut |_| true).unwrap();
    let data = &got.observed.data;
    let schema = bodyschema::schema::fit::chain_schema_of(data, Some(&nominal)).unwrap();
    let SchemaMap::Chain(c) = schema.map.clone() else {
        panic!("a chain schema")
    };
    // The follower expects the noise the fit left in the sightings: the kinematic camera's 2 mm
    // would hide a slip behind the tool's settling (7.5 to 5.2 mm over 40 looks).
    let noise_mm =
        bodyschema::schema::chain_fit::residual_noise(&c, &data.q, &data.x).unwrap() * 1e3;
    assert!(noise_mm > 0.02 && noise_mm < 1.0, "{noise_mm} mm");
    let params = AdaptParams {
        noise_mm,
        ..AdaptParams::default()
    };
    let mut adapter = ChainAdapter::after_fit(c, params, &data.q, &data.x).unwrap();
    // Judged on fixed fresh looks after each change.
    let error_now = |world: &mut MujocoWorld, adapter: &ChainAdapter| -> f64 {
        let check = babble(world, &nominal, 30, 99, None, &settle, &mut |_| true).unwrap();
        let sch = adapter.schema();
        let mut ws = sch.workspace();
        let mut pred = vec![0.0; 3];
        let mut all = Vec::new();
        for q in check.observed.data.q.chunks_exact(nominal.dof()) {
            sch.forward(&mut ws, q, &mut pred);
            all.extend_from_slice(&pred);
        }
        ErrorStats::from_positions(&all, &check.observed.truth).rmse_mm
    };
    let before = error_now(&mut world, &adapter);
    assert!(before < 1.0, "{before} mm before any change");
    // A tool welded on, then the elbow's encoder slipping 2° on top of it.
    for (what, change) in [("tool", 0), ("slip", 1)] {
        if change == 0 {
            s.body.grasp([0.0, 0.0, 40.0]).unwrap();
        } else {
            s.body.slip(6, 2.0).unwrap();
        }
        s.carry_change(&mut world).unwrap();
        let struck = error_now(&mut world, &adapter);
        assert!(struck > 5.0, "{what}: {struck} mm right after the change");
        let looks = babble(
            &mut world,
            &nominal,
            60,
            7 + change,
            None,
            &settle,
            &mut |_| true,
        )
        .unwrap();
        let d = &looks.observed.data;
        for i in 0..d.len() {
            adapter.observe(d.joints_of(i), d.positions_of(i)).unwrap();
        }
        let after = error_now(&mut world, &adapter);
        assert!(
            after < 1.5,
            "{what}: {after} mm after {} looks (was {struck})",
            d.len()
        );
    }
}

#[test]
fn a_recorded_run_shows_mujocos_own_body() {
    use bodyschema::tasks::world_run::{WorldRunParams, run};
    // The full 640×480 camera: a smaller one sees too few whole markers to learn from.
    let s = ur5();
    let nominal = s.body.nominal.clone();
    let (n, m) = (nominal.dof(), nominal.n_points());
    let mut world = s.mujoco().unwrap();
    let params = WorldRunParams {
        looks: 60,
        check_looks: 10,
        goals: 2,
        corrections: 2,
        record: true,
        ..WorldRunParams::default()
    };
    let r = run(&mut world, &nominal, &params, &mut |_, _, _| true).unwrap();
    assert_eq!(r.records.len(), r.reaches.len());
    let last = |v: &[f64], k: usize| v[v.len() - 3 * k..].to_vec();
    let dist = |a: &[f64], b: &[f64]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt();
    for (rec, x) in r.records.iter().zip(&r.reaches) {
        // Dozens of samples a reach, not a physics step each.
        assert!((5..2000).contains(&rec.t.len()), "{} samples", rec.t.len());
        assert!((dist(&last(&rec.markers, m), &x.goal) - x.closed_miss_m).abs() < 1e-12);
    }
    // The run ends where its last record does, in MuJoCo's own numbers.
    let end = r.records.last().unwrap();
    let mut truth = vec![0.0; 3 * m];
    world.true_markers(&mut truth).unwrap();
    assert_eq!(truth, last(&end.markers, m));
    let mut anchors = vec![0.0; 3 * n];
    assert!(world.true_joint_positions(&mut anchors).unwrap());
    assert_eq!(anchors, last(&end.joints, n));
    // MuJoCo's joint anchors are where the real body the model was written from has its
    // joints at the encoders' reading, seen through the camera as the markers are.
    let q = &end.q[end.q.len() - n..];
    let mut real = vec![0.0; 3 * n];
    s.body
        .joint_positions(&mut s.body.workspace(), q, &mut real)
        .unwrap();
    for (k, p) in real.chunks_exact(3).enumerate() {
        let seen = s.camera_error.ideal(p);
        let off = dist(&seen, &anchors[3 * k..]);
        assert!(
            off < 5e-4,
            "joint {k}: MuJoCo's anchor {off} m from the real body's"
        );
    }
}

fn cell(world_file: &str, scene: &str) -> bodyschema::tasks::assembly::cells::Cell<MujocoWorld> {
    let setup = WorldSetup::load(Path::new(world_file)).unwrap();
    let scene = bodyschema::tasks::scene::Scene::builtin(scene).unwrap();
    bodyschema::tasks::assembly::cells::mujoco_cell(&setup, &scene, None).unwrap()
}

#[test]
fn a_fuse_pushed_against_the_rim_is_not_seated_and_one_aligned_through_the_camera_is() {
    use bodyschema::tasks::assembly::physical::{PhysicalParams, PhysicalStage, run};
    use bodyschema::world::{PartsReferee, PartsWorld};
    let c = cell("examples/worlds/icub-arm-torso.toml", "icub-fuse-box");
    let (mut world, arm, design) = (c.world, c.arm, c.design);
    assert!(c.pusher.is_none(), "the iCub's left arm stands by");
    let layout = c.ranges.draw(3).unwrap();
    // Far from the knob, the gripper closes on nothing.
    world.reset().unwrap();
    world.place_parts(layout.fuse, layout.fuse_box).unwrap();
    assert!(!world.grip(true).unwrap());
    let p = PhysicalParams::default();
    let good = run(world.as_mut(), &arm, None, &design, &layout, &p).unwrap();
    assert!(good.success, "{good:?}");
    assert!(
        good.above_floor_mm.abs() <= 3.0 && good.max_force_n < 40.0,
        "{good:?}"
    );
    assert_eq!(good.robot_contacts, 0);
    // Told the hole is half its width off, the pipeline lowers the fuse onto the rim: MuJoCo
    // holds it up there, and the judge says so.
    let mut off = design;
    off.fiducial[0] += design.hole_half;
    let rim = run(world.as_mut(), &arm, None, &off, &layout, &p).unwrap();
    assert!(!rim.success, "{rim:?}");
    assert_eq!(rim.failed, Some(PhysicalStage::Insert), "{rim:?}");
    assert!(
        rim.above_floor_mm > 3.0 || rim.tilt_deg > 15.0,
        "held up by the rim, or toppled: {rim:?}"
    );
    let s = world.seating().unwrap();
    assert!((s.above_floor * 1e3 - rim.above_floor_mm).abs() < 1e-9);
}

#[test]
fn a_two_arm_cell_is_one_world_with_both_arms_driven_and_nothing_touching_at_rest() {
    use bodyschema::world::PartsReferee;
    let c = cell("examples/worlds/tx90l-cell.toml", "staubli-fuse-box");
    let (mut world, arm) = (c.world, c.arm);
    let pusher = c.pusher.expect("the other TX90L pushes");
    assert_eq!(pusher.arm.joints, (6..12).collect::<Vec<_>>());
    assert_eq!(pusher.marker, 1);
    let joints = world.joints().to_vec();
    assert_eq!(joints.len(), 12, "{joints:?}");
    assert!(joints[..6].iter().all(|j| !j.contains('/')));
    assert!(
        joints[6..].iter().all(|j| j.starts_with("pusher/")),
        "{joints:?}"
    );
    assert_eq!(arm.joints, (0..6).collect::<Vec<_>>());
    assert_eq!(
        world.markers().len(),
        4,
        "the hand, the pusher's finger, the knob, the fiducial"
    );
    world.reset().unwrap();
    world.reset_watch();
    let mut q = vec![0.0; 12];
    world.encoders(&mut q).unwrap();
    world.command(&q).unwrap();
    world.advance(0.5).unwrap();
    let w = world.watch();
    assert_eq!(w.robot_contacts, 0, "{w:?}");
    let look = world.look().unwrap();
    assert!(
        look.markers[2].is_some() && look.markers[3].is_some(),
        "{look:?}"
    );
}

#[test]
fn a_box_out_of_reach_is_pushed_into_it_by_the_other_arm_and_the_fuse_seated() {
    use bodyschema::tasks::assembly::physical::{Layout, PhysicalParams, run};
    let c = cell("examples/worlds/tx90l-cell.toml", "staubli-fuse-box");
    let (mut world, arm) = (c.world, c.arm);
    let pusher = c.pusher.unwrap();
    let p = PhysicalParams::default();
    // Beyond the inserting TX90L's reach: the other one pushes the box toward it.
    let layout = Layout {
        fuse: [0.6, -0.2],
        fuse_box: [1.39, 0.153],
    };
    let o = run(world.as_mut(), &arm, Some(&pusher), &c.design, &layout, &p).unwrap();
    assert!(o.pushes >= 1 && o.pushed_m > 0.015, "{o:?}");
    assert!(o.success, "{o:?}");
    assert_eq!(o.robot_contacts, 0, "{o:?}");
    // Without the other arm, the same layout fails at the push.
    let alone = run(world.as_mut(), &arm, None, &c.design, &layout, &p).unwrap();
    assert_eq!(
        alone.failed,
        Some(bodyschema::tasks::assembly::physical::PhysicalStage::Push),
        "{alone:?}"
    );
}

#[test]
fn looks_chosen_through_mujoco_keep_the_markers_in_view_and_learn_the_body() {
    use bodyschema::observe::looking::Choice;
    use bodyschema::tasks::world_run::{WorldLookingParams, learn_by_looking_in};
    let s = small(ur5());
    let mut world = s.mujoco().unwrap();
    let nominal = s.body.nominal.clone();
    let fresh = babble(
        &mut world,
        &nominal,
        24,
        9,
        None,
        &Settle::default(),
        &mut |_| true,
    )
    .unwrap()
    .observed;
    // Babbled without the check, the camera misses a marker in most looks.
    let plain = babble(
        &mut world,
        &nominal,
        30,
        3,
        None,
        &Settle::default(),
        &mut |_| true,
    )
    .unwrap();
    let params = WorldLookingParams {
        checkpoints: vec![30],
        link_radius: Some(s.scene.link_radius),
        ..WorldLookingParams::default()
    };
    let run = learn_by_looking_in(
        &mut world,
        &nominal,
        Choice::Active(Default::default()),
        &params,
        &fresh,
        &mut |_| true,
    )
    .unwrap();
    let p = &run.points[0];
    assert_eq!(p.looks, 30);
    let plain_kept = plain.observed.data.len();
    eprintln!(
        "kept {} of 30 chosen, {plain_kept} of 30 babbled; {:.3} mm",
        p.kept, p.judged.rmse_mm
    );
    assert!(
        p.kept >= plain_kept + 6,
        "{} of 30 chosen looks saw every marker, {plain_kept} of 30 babbled ones",
        p.kept
    );
    let believed =
        bodyschema::tasks::world_run::described_positions(&nominal, &fresh.data.q).unwrap();
    let described = ErrorStats::from_positions(&believed, &fresh.truth).rmse_mm;
    assert!(
        p.judged.rmse_mm < described / 20.0,
        "{} mm against the description's {described} mm",
        p.judged.rmse_mm
    );
}

#[test]
fn the_detectors_positions_are_unbiased_against_mujocos_truth() {
    // The UR5's world: a depth camera with 1.5 mm (1σ) at 1 m, markers 1.0-2.0 m away. The
    // blob's centroid alone sits outward of the centre off the optical axis, and MuJoCo's
    // own 28×16 sphere sets the surface back a quarter of a millimetre; neither may show.
    let (along, across) = detector_errors(&ur5());
    assert!(along.len() >= 120, "only {} markers seen", along.len());
    for (name, e) in [("along the ray", &along), ("outward", &across)] {
        let (mean, spread) = mean_and_scatter(e);
        eprintln!(
            "{name}: mean {:.3} mm, scatter {:.3} mm over {} markers",
            mean * 1e3,
            spread * 1e3,
            e.len()
        );
        assert!(
            mean.abs() < 0.3 * spread && spread < 1.5e-3,
            "{name}: biased {:.3} mm against a scatter of {:.3} mm",
            mean * 1e3,
            spread * 1e3
        );
    }
}

/// Every marker the detector found over 120 babbled postures of `s`'s world, with MuJoCo's
/// truth in the stated camera's frame (m).
fn detector_looks(
    s: &WorldSetup,
) -> Vec<(bodyschema::world::detect::Detection, nalgebra::Vector3<f64>)> {
    let mut world = s.mujoco().unwrap();
    let nominal = s.body.nominal.clone();
    let to_camera = s.stated_camera().unwrap().inverse();
    let postures = bodyschema::babble::babble(
        &nominal,
        &bodyschema::babble::BabbleParams {
            samples: 120,
            seed: 9,
            ..Default::default()
        },
    )
    .unwrap();
    let mut q = vec![0.0; nominal.dof()];
    let mut truth = vec![0.0; 3 * world.markers().len()];
    let mut found = Vec::new();
    for target in postures.q.chunks_exact(nominal.dof()) {
        move_to(&mut world, target, &Settle::default(), &mut q).unwrap();
        world.look().unwrap();
        world.true_markers(&mut truth).unwrap();
        for (d, t) in world.detections().iter().zip(truth.chunks_exact(3)) {
            if let Some(d) = d {
                let t = (to_camera * nalgebra::Point3::new(t[0], t[1], t[2])).coords;
                found.push((*d, t));
            }
        }
    }
    found
}

/// The detector's errors along the ray and outward from the optical axis (m), against MuJoCo's
/// truth ([`detector_looks`]).
fn detector_errors(s: &WorldSetup) -> (Vec<f64>, Vec<f64>) {
    detector_looks(s)
        .iter()
        .map(|(d, t)| {
            let e = nalgebra::Vector3::from(d.point) - t;
            let ray = t.normalize();
            let out = (ray * -ray.z - nalgebra::Vector3::new(0.0, 0.0, -1.0)).normalize();
            (e.dot(&ray), e.dot(&out))
        })
        .unzip()
}

fn mean_and_scatter(e: &[f64]) -> (f64, f64) {
    let n = e.len() as f64;
    let mean = e.iter().sum::<f64>() / n;
    let spread = (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    (mean, spread)
}

/// With exact depths, what is left is the markers' rendered surface and the fit: a hull of
/// 5,000 points on the sphere (`world::mjcf`) set its centre 0.021 mm too far on the UR5's
/// 30 mm markers and 0.012 mm on the iCub's 18 mm ones; set out to the sphere's mean radius,
/// it is within 5 µm on both.
#[test]
fn with_exact_depths_the_markers_centres_lie_within_micrometres_of_mujocos_truth() {
    for file in [
        "examples/worlds/ur5.toml",
        "examples/worlds/icub-arm-torso.toml",
    ] {
        let mut s = WorldSetup::load(Path::new(file)).unwrap();
        s.depth_noise = 0.0;
        let (along, outward) = detector_errors(&s);
        assert!(
            along.len() >= 100,
            "{file}: only {} markers seen",
            along.len()
        );
        for (name, e, limit) in [("along the ray", &along, 8e-6), ("outward", &outward, 2e-6)] {
            let (mean, spread) = mean_and_scatter(e);
            eprintln!(
                "{file}, {name}: mean {:.4} mm, scatter {:.4} mm over {} markers",
                mean * 1e3,
                spread * 1e3,
                e.len()
            );
            assert!(
                mean.abs() < limit && spread < 0.01e-3,
                "{file}, {name}: mean {:.4} mm, scatter {:.4} mm",
                mean * 1e3,
                spread * 1e3
            );
        }
    }
}

/// Babbling with the look check draws again any posture where the description puts a marker
/// outside the camera's stated view or behind a link, so fewer motions are spent on looks that
/// miss a marker; the postures it commands all pass the check.
#[test]
fn babbling_with_the_look_check_spends_fewer_motions_on_looks_that_miss_a_marker() {
    use bodyschema::observe::feasible::LookCheck;
    use bodyschema::world::babble_checked;
    let s = ur5();
    let mut world = s.mujoco().unwrap();
    let nominal = s.body.nominal.clone();
    let check = LookCheck {
        view: world.view(),
        link_radius: Some(s.scene.link_radius),
    };
    let looks = 40;
    let plain = babble(
        &mut world,
        &nominal,
        looks,
        4,
        None,
        &Settle::default(),
        &mut |_| true,
    )
    .unwrap();
    let checked = babble_checked(
        &mut world,
        &nominal,
        looks,
        4,
        &check,
        &Settle::default(),
        &mut |_| true,
    )
    .unwrap();
    eprintln!(
        "{looks} motions: plain {} missed a marker, checked {}",
        plain.incomplete, checked.incomplete
    );
    assert_eq!((plain.commanded, checked.commanded), (looks, looks));
    assert!(
        checked.incomplete * 3 <= plain.incomplete,
        "checked {} against plain {} looks missing a marker",
        checked.incomplete,
        plain.incomplete
    );
}

/// The detector states each centre's covariance from the depth and centroid errors it is told
/// of; against MuJoCo's truth, the errors' squared Mahalanobis distance averages about 3 (one
/// per axis), far and near, along the ray and across.
#[test]
fn the_detectors_stated_covariance_matches_its_errors() {
    for file in [
        "examples/worlds/ur5.toml",
        "examples/worlds/icub-arm-torso.toml",
        "examples/worlds/panda-tool.toml",
    ] {
        let s = WorldSetup::load(Path::new(file)).unwrap();
        let mut d2: Vec<(f64, f64)> = detector_looks(&s)
            .iter()
            .map(|(d, t)| {
                let e = nalgebra::Vector3::from(d.point) - t;
                let c = nalgebra::Matrix3::from_row_slice(&d.covariance);
                (t.norm(), e.dot(&(c.try_inverse().unwrap() * e)) / 3.0)
            })
            .collect();
        // The nearer half and the farther half: the stated spread follows the depth.
        d2.sort_by(|a, b| a.0.total_cmp(&b.0));
        let half = d2.len() / 2;
        let mean = |v: &[(f64, f64)]| v.iter().map(|p| p.1).sum::<f64>() / v.len() as f64;
        let (near, far) = (mean(&d2[..half]), mean(&d2[half..]));
        eprintln!(
            "{file}: squared Mahalanobis distance per axis {:.3}, near {near:.3}, far {far:.3}, \
             over {} markers",
            mean(&d2),
            d2.len()
        );
        // 0.67-0.86 in all, 0.62-0.90 by half when written: the stated errors are a little wide.
        for (name, v) in [("all", mean(&d2)), ("near", near), ("far", far)] {
            assert!((0.4..1.6).contains(&v), "{file}, {name}: {v}");
        }
    }
}
