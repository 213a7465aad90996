//! `reach --orientation` and a targets file of poses: pose goals through the front door.

use anyhow::{Context, bail};
use bodyschema::body::{Body, Orientation, PoseGoal, PoseReach, PoseTolerance, Verdict};
use bodyschema::report::Csv;

use super::{Args, parse_target};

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
    // --tolerance-mm is the pose tolerance here, not the relaxation's point tolerance.
    super::start_and_timing(a, &mut body, None)?;
    body.set_pose_tolerance(PoseTolerance::mm_deg(a.tolerance_mm, a.tolerance_deg))
        .context("--tolerance-mm / --tolerance-deg")?;
    if !a.rest.is_empty() {
        let rest: Vec<f64> = a.rest.iter().map(|d| d.to_radians()).collect();
        body.set_pose_rest(Some(&rest)).context("--rest")?;
    }
    Ok(body)
}

/// The results CSV's columns: the goal, the joints, the errors, and `extra` after them.
fn result_header(body: &Body, extra: &[&str]) -> Csv {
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
            "time_us",
        ]
        .iter()
        .chain(extra)
        .map(|s| s.to_string()),
    );
    let hs: Vec<&str> = header.iter().map(String::as_str).collect();
    Csv::new(&hs)
}

/// Goal `i`'s result row, before any extra columns.
fn result_row(i: usize, g: &PoseGoal, r: &PoseReach) -> Vec<String> {
    let mut row = vec![i.to_string()];
    row.extend(g.position_m.iter().map(|v| format!("{:.4}", v * 1e3)));
    row.extend(r.reach.q.iter().map(|v| format!("{:.5}", v.to_degrees())));
    // Errors in full: at the default tolerance they are micrometres and thousandths of a
    // degree.
    row.push(format!("{:.3e}", r.reach.residual_m * 1e3));
    row.push(format!("{:.3e}", r.orientation_error_rad.to_degrees()));
    row.push(format!("{:.3e}", r.reach.true_miss_m(g.position_m) * 1e3));
    row.push(format!("{:.3e}", r.true_orientation_error_rad.to_degrees()));
    row.push(
        if r.reach.reached() {
            "reached"
        } else {
            "out_of_reach"
        }
        .into(),
    );
    row.push(r.reach.restarts.to_string());
    row.push(format!("{:.1}", r.time_s * 1e6));
    row
}

/// Follows the pose goals of a targets CSV as a path on one branch; one result row per goal
/// followed, with each step's largest joint motion and the least the step required. Where the
/// path breaks, standard error says why and the command fails.
pub(super) fn reach_pose_path(a: &Args, goals: &[PoseGoal]) -> anyhow::Result<()> {
    let body = pose_body(a)?;
    let out = body.reach_pose_path(goals, body.start())?;
    let mut csv = result_header(&body, &["jump_deg", "joint", "required_deg"]);
    let names = body.joint_names();
    for (i, (g, s)) in goals.iter().zip(&out.steps).enumerate() {
        let mut row = result_row(i, g, &s.reach);
        row.push(format!("{:.5}", s.jump_rad.to_degrees()));
        row.push(names[s.joint].to_string());
        row.push(format!("{:.5}", s.required_rad.to_degrees()));
        csv.row(&row);
    }
    let text = csv.finish();
    match &a.out {
        Some(f) => {
            bodyschema::io::write_atomic(f, text.as_bytes())?;
            eprintln!(
                "{} of {} pose goals followed on one branch; results in {}",
                out.steps.len(),
                goals.len(),
                f.display()
            );
        }
        None => print!("{text}"),
    }
    if let Some(b) = &out.broken {
        bail!("the path breaks: {b}");
    }
    Ok(())
}

/// Reaches every pose goal of a targets CSV on all cores; one result row per goal.
pub(super) fn reach_poses(a: &Args, goals: &[PoseGoal]) -> anyhow::Result<()> {
    let body = pose_body(a)?;
    let results = body.reach_pose(goals)?;
    let mut csv = result_header(&body, &[]);
    for (i, (g, r)) in goals.iter().zip(&results).enumerate() {
        csv.row(&result_row(i, g, r));
    }
    let text = csv.finish();
    match &a.out {
        Some(f) => {
            bodyschema::io::write_atomic(f, text.as_bytes())?;
            let t = body.pose_tolerance();
            let (mm, deg) = (t.position_m * 1e3, t.orientation_rad.to_degrees());
            let within = results
                .iter()
                .zip(goals)
                .filter(|(r, g)| r.within(g, mm, deg))
                .count();
            eprintln!(
                "{} pose goals: {} reached in the body model, {} within {mm:e} mm and {deg:e}° by \
                 the description; results in {}",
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
        "  {verdict} after {} restart(s) in {:.0} µs: body model {:.3e} mm (worst pulled point), \
         {:.3e} deg; description {:.3e} mm, {:.3e} deg",
        p.reach.restarts,
        p.time_s * 1e6,
        p.reach.residual_m * 1e3,
        p.orientation_error_rad.to_degrees(),
        p.reach.true_miss_m(goal.position_m) * 1e3,
        p.true_orientation_error_rad.to_degrees()
    );
    if let Some(e) = &p.reach.sureness {
        println!("  {}", super::table::sureness_line(e));
    }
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
