//! `reach --plan`: the iCub imagines each means (an arm, with or without the torso, then a
//! stick) and says which reaches the target. Choosing among means is the task layer's policy
//! over several bodies ([`bodyschema::tasks::planner`]); each means' body is the front door's.

use anyhow::bail;
use bodyschema::body::start::is_icub;
use bodyschema::body::{Arms, ArmsSpec, Verdict};
use bodyschema::tasks::planner::ReachPlanner;

use super::{Args, parse_target};

/// `reach --plan`: which means reaches the target, imagined.
pub(super) fn plan(a: &Args, stick_mm: f64) -> anyhow::Result<()> {
    let robot = a.body.robot();
    let is_icub = robot.urdf.is_none() && robot.robot.as_deref().is_some_and(is_icub);
    if !is_icub {
        bail!("--plan chooses among the iCub's arms, torso and a stick; this robot has one chain");
    }
    if !(stick_mm.is_finite() && stick_mm >= 0.0) {
        bail!(
            "--plan {}: the stick length must be 0 (no stick) or a length in mm",
            bodyschema::io::shown(stick_mm)
        );
    }
    if a.target.is_empty() {
        bail!("--plan needs --target x,y,z (mm)");
    }
    let goal = parse_target(&a.target, "--target")?;
    // The iCub as the front door builds it: the planner's means are bodies of its arms.
    let mut spec = a.body.spec()?;
    spec.chain = None;
    spec.arms = Some(ArmsSpec {
        arms: Arms::Both,
        torso: true,
    });
    let body = spec.build()?;
    let stick = (stick_mm > 0.0).then_some(stick_mm);
    let planner = ReachPlanner::icub(body.chain().model(), body.knowledge(), stick, 1)?;
    let p = planner.plan(goal)?;
    for (i, m) in p.tried.iter().enumerate() {
        println!(
            "{:<40} {:>12}  residual {:>9.3} mm  {}{}",
            m.means.describe(),
            if m.verdict == Verdict::Reached {
                "reached"
            } else {
                "out of reach"
            },
            m.residual_mm,
            if m.within_schema {
                "inside the learnt volume"
            } else {
                "outside the learnt volume"
            },
            if p.chosen == Some(i) {
                "  <= chosen"
            } else {
                ""
            }
        );
    }
    match planner.executed(&p, goal)? {
        Some((x, e)) => println!(
            "chosen: {}; on the true body it ends at ({:.2}, {:.2}, {:.2}) mm, {e:.3} mm from the target",
            p.tried[p.chosen.unwrap_or(0)].means.describe(),
            x[0],
            x[1],
            x[2]
        ),
        None => println!(
            "no means reaches ({:.1}, {:.1}, {:.1}) mm",
            goal[0], goal[1], goal[2]
        ),
    }
    Ok(())
}
