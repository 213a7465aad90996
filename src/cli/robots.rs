use bodyschema::kinematics::{Chain, builtin};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Only this robot (default: all built-in robots).
    pub robot: Option<String>,
    /// Print joint limits too.
    #[arg(long)]
    pub limits: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let names = match a.robot {
        Some(r) => vec![r],
        None => builtin::names(),
    };
    for name in names {
        let model = builtin::load(&name)?;
        println!("{name}: {}", model.description);
        println!("  root frame: {}", model.root_frame);
        for spec in &model.chains {
            let c = Chain::named(model.clone(), &spec.name)?;
            println!(
                "  chain {:<16} {:>2} DoF  points {:<28} {}",
                spec.name,
                c.dof(),
                spec.points.join(","),
                spec.description
            );
        }
        if a.limits {
            println!("  joints (limits in deg, velocity limit in deg/s):");
            for j in &model.joints {
                let lim = match j.limits {
                    Some(l) => format!("[{:8.2}, {:8.2}]", l.min.to_degrees(), l.max.to_degrees()),
                    None => "continuous".into(),
                };
                let v = j
                    .velocity_limit
                    .map_or("-".into(), |v| format!("{:.0}", v.to_degrees()));
                println!("    {:<18} {lim}  vmax {v}", j.name);
            }
        }
        println!();
    }
    Ok(())
}
