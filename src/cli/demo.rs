use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use bodyschema::babble::{BabbleParams, babble};
use bodyschema::kinematics::{Chain, builtin};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Folder the demo writes into.
    #[arg(long, default_value = "demo-output")]
    pub out: PathBuf,
}

/// Postures shown by the demo (deg, torso pitch, roll, yaw then the 7 arm joints).
const POSTURES: &[(&str, [f64; 10])] = &[
    (
        "home (elbow at its 5.5 deg limit)",
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.5, 0.0, 0.0, 0.0],
    ),
    (
        "reach forward",
        [10.0, 0.0, 0.0, -30.0, 30.0, 0.0, 45.0, 0.0, 0.0, 0.0],
    ),
    (
        "hand up",
        [0.0, 0.0, 0.0, -45.0, 30.0, 10.0, 60.0, 0.0, -10.0, 5.0],
    ),
    (
        "torso bent forward and turned",
        [
            30.0, 10.0, -20.0, -60.0, 40.0, 20.0, 80.0, 20.0, -30.0, 10.0,
        ],
    ),
];

pub fn run(a: Args) -> anyhow::Result<()> {
    let t0 = Instant::now();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    println!("bodyschema demo: writing into {}/\n", a.out.display());
    println!("Built-in robots:");
    for name in builtin::names() {
        let m = builtin::load(&name)?;
        let chains: Vec<String> = m
            .chains
            .iter()
            .map(|c| format!("{} ({})", c.name, c.joints.len()))
            .collect();
        println!(
            "  {name:<16} {} joints; chains {}",
            m.dof(),
            chains.join(", ")
        );
    }

    let model = builtin::load("icub")?;
    let right = Chain::named(model.clone(), "right_arm_torso")?;
    let left = Chain::named(model.clone(), "left_arm_torso")?;
    println!(
        "\niCub (v1) palms for a few postures, root frame, mm (left arm mirrored: same angles):"
    );
    let (mut wr, mut wl) = (right.workspace(), left.workspace());
    let (mut xr, mut xl) = (vec![0.0; 6], vec![0.0; 6]);
    for (label, deg) in POSTURES {
        let q: Vec<f64> = deg.iter().map(|d| d.to_radians()).collect();
        right.check_limits(&q)?;
        right.positions(&mut wr, &q, &mut xr)?;
        left.positions(&mut wl, &q, &mut xl)?;
        println!("  {label}");
        println!(
            "    right palm ({:8.2}, {:8.2}, {:8.2})   left palm ({:8.2}, {:8.2}, {:8.2})",
            xr[0] * 1e3,
            xr[1] * 1e3,
            xr[2] * 1e3,
            xl[0] * 1e3,
            xl[1] * 1e3,
            xl[2] * 1e3
        );
    }

    let chain = right.with_points(&["r_palm"])?;
    let params = BabbleParams {
        samples: 20_000,
        seed: 1,
        ..BabbleParams::default()
    };
    let t = Instant::now();
    let mut data = babble(&chain, &params)?;
    data.meta.command = Some(super::command_line());
    let path = a.out.join("icub_right_arm_torso_babble.csv");
    data.write(&path)?;
    println!(
        "\nBabbled {} postures of the 10-DoF right arm + torso in {:.2} s: {}",
        data.len(),
        t.elapsed().as_secs_f64(),
        path.display()
    );
    // The shipped learnt schema against the true body.
    let schema = bodyschema::schema::shipped::load("icub-right_arm_torso")?;
    schema.check_chain(&chain)?;
    println!(
        "\nShipped body schema schemas/icub-right_arm_torso.safetensors ({} network, {} parameters):",
        schema
            .network
            .sizes()
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join("-"),
        schema.network.n_params()
    );
    let mut nws = schema.network.workspace();
    let mut xn = [0.0; 3];
    for (label, deg) in POSTURES.iter().skip(1) {
        let q: Vec<f64> = deg.iter().map(|d| d.to_radians()).collect();
        right.positions(&mut wr, &q, &mut xr)?;
        schema.network.forward(&mut nws, &q, &mut xn);
        let err =
            ((xn[0] - xr[0]).powi(2) + (xn[1] - xr[1]).powi(2) + (xn[2] - xr[2]).powi(2)).sqrt();
        println!(
            "  {label:<32} true ({:8.2}, {:8.2}, {:8.2})  schema ({:8.2}, {:8.2}, {:8.2})  error {:.2} mm",
            xr[0] * 1e3,
            xr[1] * 1e3,
            xr[2] * 1e3,
            xn[0] * 1e3,
            xn[1] * 1e3,
            xn[2] * 1e3,
            err * 1e3
        );
    }
    let workspace = bodyschema::babble::Aabb::new([-0.44, -0.05, -0.037], [-0.165, 0.15, 0.083])?;
    let stats = bodyschema::schema::eval::evaluate(&schema, &chain, 20_000, 99, Some(workspace))?;
    println!(
        "  20,000 fresh postures in its training volume: RMSE {:.3} mm, max {:.2} mm (against the true kinematics)",
        stats.rmse_mm, stats.max_mm
    );
    println!("\nDone in {:.1} s.", t0.elapsed().as_secs_f64());
    Ok(())
}
