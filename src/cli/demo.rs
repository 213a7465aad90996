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
    // A kinematic-chain schema learnt here, in a fraction of a second, from 2,000 of them.
    let mut first = data.clone();
    first.q.truncate(2000 * chain.dof());
    first.x.truncate(2000 * chain.n_outputs());
    first.meta.samples = 2000;
    let t = Instant::now();
    let learnt = bodyschema::schema::fit::chain_schema_of(&first, Some(&chain))?;
    let secs = t.elapsed().as_secs_f64();
    let whole = bodyschema::schema::eval::evaluate(&learnt, &chain, 20_000, 99, None)?;
    println!(
        "\nLearnt a kinematic-chain schema ({}) from 2,000 of them in {secs:.2} s: RMSE against \
         the true body over the whole joint range {:.1e} mm (20,000 fresh postures)",
        learnt.summary(),
        whole.rmse_mm
    );
    // The shipped schemas against the true body.
    use bodyschema::schema::shipped;
    let schema = shipped::load(shipped::ICUB)?;
    schema.check_chain(&chain)?;
    let mlp = shipped::load(shipped::ICUB_MLP)?;
    let workspace = bodyschema::babble::Aabb::new([-0.44, -0.05, -0.037], [-0.165, 0.15, 0.083])?;
    println!("\nShipped body schemas against the true body (20,000 fresh postures):");
    for (name, s) in [(shipped::ICUB, &schema), (shipped::ICUB_MLP, &mlp)] {
        let inside = bodyschema::schema::eval::evaluate(s, &chain, 20_000, 99, Some(workspace))?;
        let everywhere = bodyschema::schema::eval::evaluate(s, &chain, 20_000, 99, None)?;
        println!(
            "  {name:<28} {:<52} paper's box {:>9.4} mm, whole joint range {:>9.4} mm",
            s.summary(),
            inside.rmse_mm,
            everywhere.rmse_mm
        );
    }
    println!(
        "  (the first is the default: the demo, reach, serve and task use it; the second is the \
         paper's network, learnt in its box)"
    );
    reaching(&a, &schema, &model)?;
    acting(&a, &schema)?;
    write_index(&a)?;
    println!("\nDone in {:.1} s.", t0.elapsed().as_secs_f64());
    Ok(())
}

/// The schema moves the body: a batch of reaches judged against the true body, the torso
/// recruited for a target the arm alone cannot reach, and a bimanual reach with plots.
fn reaching(
    a: &Args,
    schema: &bodyschema::schema::Schema,
    model: &std::sync::Arc<bodyschema::kinematics::Model>,
) -> anyhow::Result<()> {
    use bodyschema::body::{Arms, Body, PointGoals, Tuning, Verdict};
    use bodyschema::report::reach_tables::trajectory_plots;

    let arm = |torso: bool| {
        Body::builtin("icub")
            .schema(schema.clone())
            .arms(Arms::Right, torso)
    };
    let body = arm(true).build()?;
    // Reachable targets: true palm positions of random postures in the training volume.
    let chain = Chain::named(model.clone(), "right_arm_torso")?.with_points(&["r_palm"])?;
    let data = babble(
        &chain,
        &BabbleParams {
            samples: 2000,
            seed: 5,
            workspace: Some(bodyschema::babble::Aabb::new(
                [-0.44, -0.05, -0.037],
                [-0.165, 0.15, 0.083],
            )?),
            ..BabbleParams::default()
        },
    )?;
    let targets: Vec<[f64; 3]> = (0..data.len())
        .map(|i| {
            let x = data.positions_of(i);
            [x[0], x[1], x[2]]
        })
        .collect();
    let t = Instant::now();
    let results = body.reach_many(&targets)?;
    let wall = t.elapsed().as_secs_f64();
    let sq: f64 = targets
        .iter()
        .zip(&results)
        .map(|(t, r)| r.true_miss_m(*t).powi(2))
        .sum();
    println!(
        "\nReaching with the schema (PMP, no matrix inversion): {} targets in the workspace in {:.0} ms \
         ({:.0} reaches/s); RMSE against the TRUE body {:.3} mm (paper: 3.073 mm)",
        targets.len(),
        wall * 1e3,
        targets.len() as f64 / wall,
        (sq / targets.len() as f64).sqrt() * 1e3
    );
    // The torso recruited: a far, low target, one relaxation each (no restarts).
    let target_mm = [-420.0, 24.0, -30.0];
    let mut recorded = Vec::new();
    for (torso, label) in [(false, "arm alone (torso frozen)"), (true, "arm + torso")] {
        let body = arm(torso).restarts(0).build()?;
        let goals = PointGoals::mm(&["r_palm"], vec![vec![target_mm]])?;
        let r = &body.reach_points(&goals)?[0];
        let rec = body.record_points(&goals, 0, r, body.relax_params().steps)?;
        recorded.push((label, rec.file));
        let d = r.true_miss_m(0, target_mm.map(|v| v * 1e-3)) * 1e3;
        println!(
            "  target ({:.0}, {:.0}, {:.0}) mm, {label:<26}: {}, true distance {d:.2} mm",
            target_mm[0],
            target_mm[1],
            target_mm[2],
            match r.verdict {
                Verdict::Reached => "reached".to_string(),
                Verdict::OutOfReach { residual_mm } =>
                    format!("out of reach, the body's best {residual_mm:.1} mm away"),
            }
        );
    }
    // Both hands at once, the left arm by the mirror rule, the torso shared, in 100 steps.
    let mut both = Body::builtin("icub")
        .schema(schema.clone())
        .arms(Arms::Both, true)
        .restarts(0)
        .build()?;
    both.tune(&Tuning {
        steps: Some(100),
        ..Tuning::default()
    })?;
    let goals = PointGoals::mm(
        &["r_palm", "l_palm"],
        vec![vec![[-300.0, 80.0, 40.0], [-300.0, -80.0, 40.0]]],
    )?;
    let r = &both.reach_points(&goals)?[0];
    let bimanual = both.record_points(&goals, 0, r, 100)?;
    let views = a.out.join("views");
    std::fs::create_dir_all(&views).with_context(|| format!("creating {}", views.display()))?;
    let mut torso_view = bodyschema::view::View::new("iCub: the torso recruited");
    let icub = torso_view.add_robot(model, nalgebra::Isometry3::identity(), &["r_palm"])?;
    for (label, rec) in &recorded {
        let layer = if label.starts_with("arm +") {
            "executed"
        } else {
            *label
        };
        bodyschema::view::reach::add_reach(
            &mut torso_view,
            icub,
            model,
            rec,
            layer,
            &format!("{label}: "),
        )?;
    }
    torso_view.write_html(&views.join("torso-recruited.html"))?;
    bodyschema::view::reach::view(model, &bimanual.file, "iCub: a bimanual mirror reach")?
        .write_html(&views.join("bimanual-reach.html"))?;
    let plot = a.out.join("bimanual_reach.svg");
    let net = &both.twin().body;
    let palms = [net.point_index("r_palm")?, net.point_index("l_palm")?];
    trajectory_plots(&plot, net, &bimanual.trajectory, &palms, "bimanual reach")?;
    bodyschema::io::write_atomic(
        &a.out.join("bimanual_reach.csv"),
        bimanual.file.to_csv().as_bytes(),
    )?;
    println!(
        "  bimanual mirror reach to (-300, ±80, 40) mm in τ = 1 s: {:?}, model residual {:.4} mm; \
         {} (+ -xyz, -joints), bimanual_reach.csv",
        r.verdict,
        r.residual_m * 1e3,
        plot.display()
    );
    Ok(())
}

/// `index.html`: the demo's 3D views and figures, one link each.
fn write_index(a: &Args) -> anyhow::Result<()> {
    use bodyschema::view::IndexEntry;
    let entry = |href: &str, title: &str, description: &str| IndexEntry {
        href: href.into(),
        title: title.into(),
        description: description.into(),
    };
    let entries = [
        entry(
            "views/torso-recruited.html",
            "The torso recruited (3D)",
            "A far, low target: the arm alone (translucent) stops short; arm and torso together \
             reach it. The schema's predicted palm (dashed) beside the true one.",
        ),
        entry(
            "views/bimanual-reach.html",
            "A bimanual mirror reach (3D)",
            "Both palms to targets 160 mm apart, the torso shared, 17 joints.",
        ),
        entry(
            "views/assembly.html",
            "The fuse-box assembly (3D)",
            "One trial on the iCub: reach above the fuse, close in by the hand-fuse loop, lift, \
             carry over the box, align by the perception loop, insert.",
        ),
        entry(
            "bimanual_reach.svg",
            "Bimanual reach paths (SVG)",
            "x-y and x-z paths of both palms.",
        ),
        entry(
            "assembly/assembly-trial0.svg",
            "The fuse-box assembly (SVG)",
            "One trial: reach, grasp, push, carry over the box, align, insert.",
        ),
        entry(
            "act/fig8-alignment-loop.svg",
            "Alignment loop (SVG)",
            "Fig. 8: the perception loop.",
        ),
        entry(
            "act/fig10-bump-path.svg",
            "Bump paths (SVG)",
            "Fig. 10: paths over obstacles.",
        ),
        entry("summary.md", "Summary (Markdown)", "The demo's figures."),
    ];
    let html = bodyschema::view::index(
        "bodyschema demo",
        "What the demo wrote. The 3D views open offline in any browser with WebGL: drag to turn, \
         scroll to zoom, play to replay.",
        &entries,
    );
    let path = a.out.join("index.html");
    bodyschema::io::write_atomic(&path, html.as_bytes())?;
    println!("  index: {}", path.display());
    Ok(())
}

/// A relaxation of the built-in iCub known by its shipped schema, as a trajectory file holds it.
/// Acting in the world: the fuse-box assembly (with a push and the alignment loop), its success
/// over random layouts, and the alignment loop and obstacle figures at small sizes.
fn acting(a: &Args, schema: &bodyschema::schema::Schema) -> anyhow::Result<()> {
    use super::report as run_report;
    use bodyschema::report::ReportDir;
    use bodyschema::tasks::experiments::act::ActReportConfig;
    use bodyschema::tasks::scene::Scene;

    let scene = Scene::icub_cell();
    let command = super::command_line();
    let cell = bodyschema::tasks::assembly::Workcell::for_scene(&scene, Some(schema))?;
    let one = ReportDir::create(&a.out.join("assembly"))?;
    let s1 = run_report::assembly(&scene, &cell, 1, 3, &one, &command, &|| {})?;
    println!(
        "\nThe fuse-box assembly (scene icub-fuse-box; seen positions: 15 mm shared bias, 2 mm \
         noise): {}; the fuse is picked, carried over the box on a bump path, aligned by the \
         perception loop and inserted: pick {}, insertion {}; {}",
        if s1.pushed > 0.0 {
            "imagination finds the box out of the right hand's reach, so the left hand pushes it"
        } else {
            "the box is within the right hand's reach"
        },
        if s1.pick > 0.0 { "yes" } else { "no" },
        if s1.insertion > 0.0 { "yes" } else { "no" },
        one.path("assembly-trial0.svg").display()
    );
    // The same trial in 3D (run_trials' seed for trial 0 of seed 3).
    let o = cell.run(&scene, 3 * 7, &cell.params())?;
    bodyschema::view::assembly::view(&scene, &cell, &o, "iCub: the fuse-box assembly")?
        .write_html(&a.out.join("views").join("assembly.html"))?;
    let many = ReportDir::create(&a.out.join("assembly-200"))?;
    let s = run_report::assembly(&scene, &cell, 200, 1, &many, &command, &|| {})?;
    println!(
        "  200 random layouts: pick {:.1} %, insertion {:.1} %, overall {:.1} % (box pushed in \
         {:.1} %; paper, real iCub: 70 / 70 / 60 %)",
        100.0 * s.pick,
        100.0 * s.insertion,
        100.0 * s.overall,
        100.0 * s.pushed
    );
    let act = ReportDir::create(&a.out.join("act"))?;
    let cfg = ActReportConfig::icub().quick();
    let mut quiet = |_: &str| {};
    let rows = run_report::alignment(&cfg, schema, &act, &command, &mut quiet)?;
    if let Some(r) = rows
        .iter()
        .find(|r| r.bias_mm == 15.0 && r.noise_mm == 2.0 && r.pooled)
    {
        println!(
            "  alignment loop, {} trials at 15 mm bias / 2 mm noise: {:.1} % within 5 mm in {:.1} \
             loops; {}",
            r.trials,
            100.0 * r.success,
            r.mean_loops,
            act.path("fig8-alignment-loop.svg").display()
        );
    }
    let o = run_report::avoidance(&cfg, schema, &act, &command, &mut quiet)?;
    println!(
        "  bump paths over obstacles, {} layouts: {} collisions, min true clearance {:.1} mm; {}",
        o.with_path,
        o.collisions,
        o.min_true_clearance_mm,
        act.path("fig10-bump-path.svg").display()
    );
    let summary = format!(
        "# bodyschema demo summary\n\nCommand: `{command}`\n\n\
         | what | figure |\n|---|---|\n\
         | assembly, 200 random layouts: pick / insertion / overall | {:.1} / {:.1} / {:.1} % (paper, real iCub: 70 / 70 / 60 %) |\n\
         | alignment loop, 15 mm bias / 2 mm noise, {} trials | {:.1} % within 5 mm |\n\
         | bump paths, {} layouts | {} collisions, min clearance {:.1} mm |\n\n\
         Images: `assembly/assembly-trial0.svg`, `act/fig8-alignment-loop.svg`, \
         `act/fig8-fuse-path.svg`, `act/fig10-bump-path.svg`, `bimanual_reach*.svg`.\n",
        100.0 * s.pick,
        100.0 * s.insertion,
        100.0 * s.overall,
        cfg.trials,
        rows.iter()
            .find(|r| r.bias_mm == 15.0 && r.noise_mm == 2.0 && r.pooled)
            .map_or(f64::NAN, |r| 100.0 * r.success),
        o.with_path,
        o.collisions,
        o.min_true_clearance_mm
    );
    bodyschema::io::write_atomic(&a.out.join("summary.md"), summary.as_bytes())?;
    println!("  summary: {}", a.out.join("summary.md").display());
    Ok(())
}
