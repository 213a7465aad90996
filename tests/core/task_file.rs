//! Task files: the shipped examples reach; bad files are errors naming the field.

use std::path::Path;

use bodyschema::pmp::task_file::Task;
use bodyschema::pmp::{Relaxation, Verdict};

fn run(file: &str) -> (Task, Vec<f64>, bodyschema::pmp::Summary) {
    let task = Task::load(Path::new(file)).unwrap();
    let mut relax = Relaxation::new(&task.network);
    let s = relax
        .relax(&task.fields, &task.start, &task.params, None)
        .unwrap();
    let q = relax.posture().to_vec();
    (task, q, s)
}

#[test]
fn example_tasks_reach_their_goals() {
    let (task, q, s) = run("examples/tasks/icub-bimanual.toml");
    assert_eq!(s.verdict, Verdict::Reached);
    assert_eq!(task.network.dof(), 17);
    // Mirror goals with the mirror rule: mirrored arms, torso roll and yaw still.
    assert!(q[1].abs() < 1e-6 && q[2].abs() < 1e-6);
    for k in 0..7 {
        assert!((q[3 + k] - q[10 + k]).abs() < 1e-6);
    }
    // The learnt body's true hands land within 2 mm.
    let truth = task.exact_twin().unwrap();
    let mut ws = truth.workspace();
    truth.positions(&mut ws, &q).unwrap();
    for g in &task.fields.attractors {
        let p = g.point;
        let d: f64 = (0..3)
            .map(|k| (ws.x[3 * p + k] - g.target[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(d < 2.0, "{d}");
    }
    let (task, q, s) = run("examples/tasks/icub-reach-from-above.toml");
    assert_eq!(s.verdict, Verdict::Reached);
    assert!(
        q.iter()
            .zip(&task.network.limits)
            .all(|(v, l)| l.contains(*v))
    );
}

fn err(text: &str) -> String {
    Task::parse(text, Path::new("t.toml"))
        .unwrap_err()
        .to_string()
}

const HEAD: &str = r#"
format = "bodyschema-task/1"
robot = "icub"
[[segment]]
name = "arm"
joints = ["r_shoulder_pitch", "r_shoulder_roll", "r_shoulder_yaw", "r_elbow", "r_wrist_prosup", "r_wrist_pitch", "r_wrist_yaw"]
"#;

#[test]
fn bad_task_files_name_the_field() {
    let ok_tail = r#"
[[effector]]
name = "hand"
segments = ["arm"]
body = "exact"
points = ["r_palm"]
[[goal]]
point = "r_palm"
target_mm = [-250, 100, 50]
"#;
    assert!(Task::parse(&format!("{HEAD}{ok_tail}"), Path::new("t.toml")).is_ok());
    let e = err(&format!("{HEAD}{ok_tail}\nspeed = 3\n"));
    assert!(e.contains("t.toml") && e.contains("speed"), "{e}");
    let e = err(&HEAD.replace("bodyschema-task/1", "v0").to_string());
    assert!(e.contains("format") || e.contains("effector"), "{e}");
    let e = err(&format!("{}{ok_tail}", HEAD.replace("r_elbow", "r_knee")));
    assert!(e.contains("r_knee"), "{e}");
    let e = err(&format!(
        "{HEAD}{}",
        ok_tail.replace("\"arm\"]", "\"legs\"]")
    ));
    assert!(e.contains("legs"), "{e}");
    let e = err(&format!(
        "{HEAD}{}",
        ok_tail.replace("[-250, 100, 50]", "[1, 2]")
    ));
    assert!(e.contains("target_mm"), "{e}");
    let e = err(&format!(
        "{HEAD}{}",
        ok_tail.replace(
            "body = \"exact\"",
            "body = \"shipped:icub-right_arm_torso\""
        )
    ));
    assert!(e.contains("torso_pitch") && e.contains("hand"), "{e}");
    let e = err(&format!("{HEAD}{ok_tail}\n[time]\ntau_s = -1\n"));
    assert!(e.contains("tau"), "{e}");
    let e = err(&format!("{HEAD}admittance = [1, 2]\n{ok_tail}"));
    assert!(e.contains("admittance"), "{e}");
}
