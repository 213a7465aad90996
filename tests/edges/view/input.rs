//! What a scene refuses: every number a caller gives the `add_*` methods (or writes into the
//! public fields) is checked, and bad ones are an `Error::Invalid` that names the value, never
//! a panic or a NaN on the page.

use bodyschema::Error;
use bodyschema::kinematics::builtin;
use bodyschema::tasks::geometry::Shape;
use bodyschema::view::{RobotId, Solid, View};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

/// The error's text, which must be `Error::Invalid` and contain every one of `want`.
fn refused(r: bodyschema::Result<impl std::fmt::Debug>, want: &[&str]) {
    match r {
        Err(Error::Invalid(m)) => {
            for w in want {
                assert!(m.contains(w), "'{m}' does not name '{w}'");
            }
        }
        other => panic!("expected Error::Invalid naming {want:?}, got {other:?}"),
    }
}

/// A scene with one robot that moves over [0, 1] s.
fn scene() -> View {
    let model = builtin::load("staubli-tx90l").unwrap();
    let mut v = View::new("input");
    let arm = v
        .add_robot(&model, Isometry3::identity(), &["tcp"])
        .unwrap();
    v.add_motion(arm, "executed", &[0], &[0.0, 1.0], &[0.0, 0.5])
        .unwrap();
    v
}

#[test]
fn approaches_refuse_non_finite_numbers_and_times_outside_the_timeline() {
    let mut v = scene();
    let (a, b) = ([0.1, 0.2, 0.3], [0.4, 0.2, 0.3]);
    refused(
        v.add_approach("x", [f64::NAN, 0.0, 0.0], b, 0.1, 0.5),
        &["approach 'x' point a", "NaN", "not finite"],
    );
    refused(
        v.add_approach("x", a, [0.0, f64::INFINITY, 0.0], 0.1, 0.5),
        &["approach 'x' point b", "inf"],
    );
    refused(
        v.add_approach("x", a, b, f64::NEG_INFINITY, 0.5),
        &["approach 'x'", "distance -inf m"],
    );
    refused(
        v.add_approach("x", a, b, 0.1, f64::NAN),
        &["approach 'x'", "time NaN s"],
    );
    assert!(v.approaches.is_empty(), "a refused approach was kept");
    // Within the timeline, and a negative distance (overlapping bodies), are fine.
    v.add_approach("in", a, b, -0.01, 1.0).unwrap();
    v.to_html().unwrap();
    // Outside it: refused when the page is made, naming the time and the timeline.
    v.add_approach("late", a, b, 0.1, 5.0).unwrap();
    refused(
        v.to_html(),
        &[
            "approach 'late'",
            "time 5 s",
            "outside the timeline [0, 1] s",
        ],
    );
    v.approaches.pop();
    v.add_approach("early", a, b, 0.1, -0.5).unwrap();
    refused(v.to_json(), &["approach 'early'", "time -0.5 s"]);
    // Written into the fields: still refused, not drawn.
    v.approaches.pop();
    v.approaches[0].a[2] = f64::NAN;
    refused(
        v.write_html(&std::env::temp_dir().join("never.html")),
        &["approach 'in' point a"],
    );
    // A page without a timeline takes an approach at any (finite) time.
    let mut still = View::new("still");
    still.add_approach("any", a, b, 0.1, 42.0).unwrap();
    still.to_html().unwrap();
}

#[test]
fn robots_goals_volumes_and_solids_refuse_bad_numbers() {
    let model = builtin::load("staubli-tx90l").unwrap();
    let mut v = scene();
    // Robot ids out of range, each naming the id and how many there are.
    let ghost = RobotId(3);
    refused(
        v.add_motion(ghost, "executed", &[0], &[0.0], &[0.0]),
        &["robot 3, but the view has 1 robots"],
    );
    refused(
        v.set_link_radius(ghost, 0.02),
        &["robot 3, but the view has 1 robots"],
    );
    refused(
        v.follow(ghost, "/ws", &[], &[]),
        &["robot 3, but the view has 1 robots"],
    );
    v.motions[0].robot = 7;
    refused(v.to_html(), &["robot 7, but the view has 1 robots"]);
    v.motions[0].robot = 0;
    // A base that is not a pose.
    let bad_base = Isometry3::from_parts(
        Translation3::new(0.0, f64::NAN, 0.0),
        UnitQuaternion::identity(),
    );
    refused(
        v.add_robot(&model, bad_base, &["tcp"]),
        &["base pose", "NaN", "not finite"],
    );
    assert_eq!(v.robots.len(), 1);

    // Goals are checked when the page is made (add_goal returns nothing).
    let mut g = scene();
    g.add_goal("g", [0.1, f64::NAN, 0.0], None);
    refused(g.to_html(), &["goal 'g' position", "NaN"]);
    let mut g = scene();
    g.add_goal("g", [0.1, 0.0, 0.0], Some([0.0, 0.0, 0.0]));
    refused(g.to_html(), &["goal 'g' axis [0.0, 0.0, 0.0] is zero"]);
    let mut g = scene();
    g.add_goal("g", [0.1, 0.0, 0.0], Some([0.0, 0.0, -4.0]));
    assert_eq!(
        g.goals[0].axis,
        Some([0.0, 0.0, -1.0]),
        "the axis is normalised"
    );
    g.to_html().unwrap();

    // Volumes: finite corners in order.
    refused(
        v.add_volume("box", [0.0, 0.0, 0.0], [0.1, f64::INFINITY, 0.1]),
        &["volume 'box' max", "inf"],
    );
    refused(
        v.add_volume("box", [0.0, 0.3, 0.0], [0.1, 0.2, 0.1]),
        &["volume 'box'", "above max", "along y"],
    );
    v.add_volume("box", [0.0, 0.0, 0.0], [0.1, 0.1, 0.1])
        .unwrap();

    // Solids: finite, sizes above zero.
    refused(
        v.add_solid(
            "ball",
            "#fff",
            Solid::Sphere {
                center: [0.0; 3],
                radius: -0.1,
            },
        ),
        &["solid 'ball'", "radius -0.1 is not above zero"],
    );
    refused(
        v.add_solid(
            "crate",
            "#fff",
            Solid::Box {
                center: [0.0, 0.0, f64::NAN],
                size: [0.1; 3],
            },
        ),
        &["solid 'crate' centre", "NaN"],
    );
    refused(
        v.add_solid_track(
            "can",
            "#fff",
            Solid::Cylinder {
                base: [0.0; 3],
                radius: 0.1,
                height: 0.0,
            },
            &[0.0],
            &[[0.0; 3]],
        ),
        &["solid 'can'", "height 0 is not above zero"],
    );
    let can = Solid::Cylinder {
        base: [0.0; 3],
        radius: 0.1,
        height: 0.2,
    };
    refused(
        v.add_solid_track("can", "#fff", can.clone(), &[0.0, 1.0], &[[0.0; 3]]),
        &["solid 'can'", "1 offsets for 2 times"],
    );
    refused(
        v.add_solid_motion(
            "can",
            "#fff",
            can.clone(),
            &[0.0, 1.0],
            &[[0.0; 3]; 2],
            Some(&[UnitQuaternion::identity()]),
        ),
        &["solid 'can'", "1 rotations for 2 times"],
    );
    let nan_turn = UnitQuaternion::new_unchecked(Quaternion::new(f64::NAN, 0.0, 0.0, 1.0));
    refused(
        v.add_solid_motion(
            "can",
            "#fff",
            can.clone(),
            &[0.0],
            &[[0.0; 3]],
            Some(&[nan_turn]),
        ),
        &["solid 'can'", "rotation", "at sample 0 is not finite"],
    );
    refused(
        v.add_solid_track("can", "#fff", can, &[1.0, 0.5], &[[0.0; 3]; 2]),
        &["solid 'can'", "time 0.5 at sample 1 does not follow 1"],
    );
    // Shapes (add_shape returns nothing) are checked when the page is made.
    v.add_shape(
        "obstacle",
        "#fff",
        &Shape::Sphere {
            center_mm: [0.0, 0.0, f64::NAN],
            radius_mm: 10.0,
        },
    );
    refused(v.to_html(), &["solid 'obstacle' centre", "NaN"]);
    v.solids.pop();
    // What was refused was not kept, and the rest makes a page with no NaN in it.
    let json: serde_json::Value = serde_json::from_str(&v.to_json().unwrap()).unwrap();
    assert!(!has_null_number(&json), "{json}");
}

/// Whether a list holds a null: serde_json writes a NaN or an infinity as null.
fn has_null_number(v: &serde_json::Value) -> bool {
    match v {
        serde_json::Value::Array(a) => a.iter().any(|x| x.is_null() || has_null_number(x)),
        serde_json::Value::Object(o) => o.values().any(has_null_number),
        _ => false,
    }
}
