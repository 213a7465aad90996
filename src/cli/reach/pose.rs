//! `reach --orientation` and a targets file of poses: pose goals through the front door.

use anyhow::{Context, bail};
use bodyschema::body::{Body, Orientation, PoseGoal, Verdict};
use bodyschema::report::Csv;

use super::{Args, parse_target, start_and_timing};

/// The body for pose goals: the robot and arm chosen, known as asked, with its hand's markers,
/// the relaxation options and the start posture applied.
fn pose_body(a: &Args) -> anyhow::Result<Body> {
    let robot = a.body.robot();
    if robot.urdf.is_some() && robot.tip.len() != 1 {
        bail!("pose goals with --urdf take one --tip LINK: the hand");
    }
    let mut spec = a.body.spec()?;
    if robot.icub_arms() {
        let side = match a.arm.as_str() {
            "right" => "right",
            "left" => "left",
            other => bail!("pose goals: --arm {other}: one arm, right or left"),
        };
        spec.chain = Some(if a.no_torso {
            format!("{side}_arm")
        } else {
            format!("{side}_arm_torso")
        });
    }
    spec.pose_goals_m = Some(0.1);
    spec.restarts = a.restarts;
    let mut body = spec.build()?;
    start_and_timing(a, &mut body)?;
    Ok(body)
}

/// Reaches every pose goal of a targets CSV on all cores; one result row per goal.
pub(super) fn reach_poses(a: &Args, goals: &[PoseGoal]) -> anyhow::Result<()> {
    let body = pose_body(a)?;
    let results = body.reach_pose(goals)?;
    let mut header: Vec<String> = ["target", "x_mm", "y_mm", "z_mm"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    header.extend(body.joint_names().iter().map(|j| format!("{j}_deg")));
    header.extend(
        [
            "residual_mm",
            "orientation_error_deg",
            "true_error_mm",
            "true_orientation_error_deg",
            "verdict",
            "restarts",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    let hs: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut csv = Csv::new(&hs);
    for (i, (g, r)) in goals.iter().zip(&results).enumerate() {
        let mut row = vec![i.to_string()];
        row.extend(g.position_m.iter().map(|v| format!("{:.4}", v * 1e3)));
        row.extend(r.reach.q.iter().map(|v| format!("{:.5}", v.to_degrees())));
        row.push(format!("{:.4}", r.reach.residual_m * 1e3));
        row.push(format!("{:.4}", r.orientation_error_rad.to_degrees()));
        row.push(format!("{:.4}", r.reach.true_miss_m(g.position_m) * 1e3));
        row.push(format!("{:.4}", r.true_orientation_error_rad.to_degrees()));
        row.push(
            if r.reach.reached() {
                "reached"
            } else {
                "out_of_reach"
            }
            .into(),
        );
        row.push(r.reach.restarts.to_string());
        csv.row(&row);
    }
    let text = csv.finish();
    match &a.out {
        Some(f) => {
            bodyschema::io::write_atomic(f, text.as_bytes())?;
            let within = results
                .iter()
                .zip(goals)
                .filter(|(r, g)| r.within(g, 1.0, 1.0))
                .count();
            eprintln!(
                "{} pose goals: {} reached in the body model, {} within 1 mm and 1° by the \
                 description; results in {}",
                goals.len(),
                results.iter().filter(|r| r.reach.reached()).count(),
                within,
                f.display()
            );
        }
        None => print!("{text}"),
    }
    Ok(())
}

pub(super) fn reach_pose(a: &Args, orientation: &str) -> anyhow::Result<()> {
    let orientation = Orientation::parse(orientation).context("--orientation")?;
    let target = parse_target(&a.target, "--target")?;
    let body = pose_body(a)?;
    let goal = PoseGoal {
        position_m: target.map(|v| v * 1e-3),
        orientation,
    };
    let p = body
        .reach_pose(std::slice::from_ref(&goal))?
        .pop()
        .expect("one goal, one result");
    let names = body.joint_names();
    println!(
        "{} ({} joints, {}), pose goal at {:?} mm",
        body.chain().name(),
        body.dof(),
        if body.schema().is_some() {
            "schema"
        } else {
            "exact"
        },
        target
    );
    let verdict = match p.reach.verdict {
        Verdict::Reached => "reached".to_string(),
        Verdict::OutOfReach { residual_mm } => format!("out of reach ({residual_mm:.3} mm)"),
    };
    println!(
        "  {verdict} after {} restart(s): body model {:.3} mm, {:.3} deg; description {:.3} mm, {:.3} deg",
        p.reach.restarts,
        p.reach.residual_m * 1e3,
        p.orientation_error_rad.to_degrees(),
        p.reach.true_miss_m(goal.position_m) * 1e3,
        p.true_orientation_error_rad.to_degrees()
    );
    let chain = body.chain();
    for ((n, q), &j) in names.iter().zip(&p.reach.q).zip(chain.joint_indices()) {
        if chain.model().joints[j].kind.is_rotational() {
            println!("  {n:>20} {:>9.3} deg", q.to_degrees());
        } else {
            println!("  {n:>20} {:>9.4} m", q);
        }
    }
    Ok(())
}
