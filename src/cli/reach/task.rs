//! `reach --task FILE`: a task file (bodyschema-task/1) relaxed as it is written. A task file
//! describes a PMP network itself (its segments, effectors, fields and timing), not a robot's
//! body, so it is read and relaxed by the PMP core ([`bodyschema::pmp::task_file`]), not the
//! front door.

use std::path::Path;

use anyhow::bail;
use bodyschema::pmp::task_file::Task;
use bodyschema::pmp::{Relaxation, Trajectory, Verdict};
use bodyschema::report::reach_tables;

use super::Args;

pub(super) fn run_task(a: &Args, file: &Path) -> anyhow::Result<()> {
    let task = Task::load(file)?;
    let net = &task.network;
    let truth = task.exact_twin()?;
    let mut relax = Relaxation::new(net);
    let mut traj = Trajectory::default();
    let mut params = task.params.clone();
    if a.view.is_some() {
        bail!(
            "--view draws a reach of a named robot; for a task file, write --trajectory and run `bodyschema view FILE --robot ...`"
        );
    }
    let record = a.trajectory.is_some() || a.plot.is_some();
    if record {
        params.steps = a.trajectory_steps;
    }
    let t = std::time::Instant::now();
    let s = relax.relax(
        &task.fields,
        &task.start,
        &params,
        record.then_some(&mut traj),
    )?;
    let us = t.elapsed().as_secs_f64() * 1e6;
    let mut tws = truth.workspace();
    truth.positions(&mut tws, relax.posture())?;
    match s.verdict {
        Verdict::Reached => println!("reached (body model residual {:.4} mm)", s.residual_mm),
        Verdict::OutOfReach { residual_mm } => {
            println!("out of reach: the body's best is {residual_mm:.2} mm from a goal (model)")
        }
    }
    for g in &task.fields.attractors {
        let p = g.point;
        let m = &relax.points()[3 * p..3 * p + 3];
        let tr = &tws.x[3 * p..3 * p + 3];
        let d = (0..3)
            .map(|k| (tr[k] - g.target[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        println!(
            "  {}: target ({:.2}, {:.2}, {:.2}) mm, model ({:.2}, {:.2}, {:.2}), true ({:.2}, {:.2}, {:.2}): {d:.3} mm",
            net.points[p],
            g.target[0],
            g.target[1],
            g.target[2],
            m[0],
            m[1],
            m[2],
            tr[0],
            tr[1],
            tr[2]
        );
    }
    println!("  final joints (deg):");
    for (j, v) in net.joints.iter().zip(relax.posture()) {
        println!("    {j:<18} {:9.3}", v.to_degrees());
    }
    println!("  {} steps, {us:.1} µs", s.steps);
    if let Some(f) = &a.trajectory {
        let targets: Vec<(String, [f64; 3])> = task
            .fields
            .attractors
            .iter()
            .map(|g| (net.points[g.point].clone(), g.target.into()))
            .collect();
        traj.to_file(net, None, None, &targets)
            .write_as(f)
            .map_err(|e| anyhow::anyhow!("--trajectory {e}"))?;
        eprintln!("trajectory: {}", f.display());
    }
    if let Some(f) = &a.plot {
        let pts: Vec<usize> = task.fields.attractors.iter().map(|g| g.point).collect();
        reach_tables::trajectory_plots(f, net, &traj, &pts, "reach")?;
        eprintln!("plot: {}", f.display());
    }
    Ok(())
}
