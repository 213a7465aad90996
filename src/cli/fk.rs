use super::robot::RobotArgs;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub robot: RobotArgs,
    /// Joint values in chain order, comma-separated (rad, or deg with --deg).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        required = true
    )]
    pub joints: Vec<f64>,
    /// Joint values are in degrees.
    #[arg(long)]
    pub deg: bool,
    /// Accept joint values outside the joint limits (the raw kinematic model).
    #[arg(long)]
    pub allow_outside_limits: bool,
    /// Print JSON (positions in m) instead of a table (mm).
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    // The description as the front door builds it: the chain named (or the robot's first)
    // with every point it names.
    let mut spec = a.robot.spec()?;
    spec.every_chain_point = true;
    let body = spec.build()?;
    let chain = body.chain();
    let q: Vec<f64> = if a.deg {
        a.joints.iter().map(|v| v.to_radians()).collect()
    } else {
        a.joints.clone()
    };
    if a.allow_outside_limits {
        chain.check_joints(&q)?;
    } else {
        chain.check_limits(&q).map_err(|e| {
            anyhow::anyhow!("{e} (--allow-outside-limits evaluates the raw model there)")
        })?;
    }
    let mut ws = chain.workspace();
    let mut x = vec![0.0; chain.n_outputs()];
    chain.positions(&mut ws, &q, &mut x)?;
    let names: Vec<&str> = chain.point_names().collect();
    if a.json {
        let points: serde_json::Map<String, serde_json::Value> = names
            .iter()
            .zip(x.chunks(3))
            .map(|(n, p)| (n.to_string(), serde_json::json!(p)))
            .collect();
        let out = serde_json::json!({
            "robot": chain.model().name,
            "chain": chain.name(),
            "joints": chain.joint_names().zip(&q).map(|(n, v)| (n.to_string(), serde_json::json!(v))).collect::<serde_json::Map<_, _>>(),
            "positions_m": points,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("{} / {} (root frame, mm)", chain.model().name, chain.name());
        for (n, p) in names.iter().zip(x.chunks(3)) {
            println!(
                "  {n:<12} x {:10.3}  y {:10.3}  z {:10.3}",
                p[0] * 1e3,
                p[1] * 1e3,
                p[2] * 1e3
            );
        }
    }
    Ok(())
}
