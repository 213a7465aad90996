//! The body as it really is: schemas learnt from what a camera sees of a perturbed
//! body, against the description; reaching camera-seen targets; following changes online.
//! Every error is against the TRUE, perturbed body as a perfect camera at the real camera's pose
//! would see it.

use std::time::Instant;

use super::{Csv, ReportDir, plot};
use crate::babble::{BabbleParams, babble};
use crate::error::Result;
use crate::observe::camera::Camera;
use crate::observe::real_body::RealBody;
use crate::observe::{babble_seen, evaluate, evaluate_nominal, track};
use crate::pmp::batch::{BatchParams, Goal, reach_all};
use crate::pmp::preset::{self, Knowledge};
use crate::pmp::{JointField, RelaxParams, Stiffness};
use crate::schema::Schema;
use crate::schema::adapt::ChainAdapter;
use crate::schema::fit::chain_schema_of;

/// What the report runs.
#[derive(Debug, Clone)]
pub struct RealReportConfig {
    /// Observation counts of the learning curve.
    pub sizes: Vec<usize>,
    /// Fresh readings every schema is scored on.
    pub eval_samples: usize,
    /// Camera-seen targets reached per body.
    pub targets: usize,
    /// Observations streamed after each change.
    pub after_change: usize,
    /// Streams per change for its statistics.
    pub change_streams: usize,
    /// The folder of the example body and camera files.
    pub examples: std::path::PathBuf,
    /// Reaches per way when acting on the real iCub.
    pub acting_reaches: usize,
    /// Alignment trials per way when acting on the real iCub.
    pub acting_aligns: usize,
    /// Assembly trials per way when acting on the real iCub.
    pub acting_assemblies: usize,
    /// Assembly trials per way in the two-arm Staubli cell.
    pub acting_pair_assemblies: usize,
    /// The built-in scene of the iCub cell (the one `bodyschema task` runs).
    pub icub_scene: String,
}

impl Default for RealReportConfig {
    fn default() -> Self {
        RealReportConfig {
            sizes: vec![50, 100, 200, 500, 2000],
            eval_samples: 20_000,
            targets: 1000,
            after_change: 300,
            change_streams: 20,
            examples: "examples/real".into(),
            acting_reaches: 1000,
            acting_aligns: 500,
            acting_assemblies: 1000,
            acting_pair_assemblies: 200,
            icub_scene: "icub-fuse-box".into(),
        }
    }
}

impl RealReportConfig {
    /// Small sizes, to check the pipeline in seconds.
    pub fn quick(mut self) -> Self {
        self.sizes = vec![100, 500];
        self.eval_samples = 2000;
        self.targets = 100;
        self.after_change = 80;
        self.change_streams = 3;
        self.acting_reaches = 60;
        self.acting_aligns = 6;
        self.acting_assemblies = 6;
        self.acting_pair_assemblies = 4;
        self
    }
}

fn learn(body: &RealBody, camera: &Camera, frames: usize, seed: u64) -> Result<(Schema, f64)> {
    let seen = babble_seen(body, camera, frames, seed, None)?;
    let t = Instant::now();
    let s = chain_schema_of(&seen.data, Some(&body.nominal))?;
    Ok((s, t.elapsed().as_secs_f64()))
}

/// Reach camera-seen targets (true postures' points as the camera sees them) with `knowledge`;
/// the RMSE (mm) and the share within 1 mm of where the true hand then is, as seen.
fn reach_seen(
    body: &RealBody,
    camera: &Camera,
    knowledge: &Knowledge,
    targets: usize,
) -> Result<(f64, f64)> {
    let twin = preset::chain_twin(&body.nominal, knowledge)?;
    let net = &twin.body;
    let perfect = camera.clean();
    let goals_seen = babble_seen(body, &perfect, targets, 4242, None)?;
    let goals: Vec<Goal> = goals_seen
        .truth
        .chunks_exact(3)
        .map(|p| Goal {
            targets: vec![[p[0] * 1e3, p[1] * 1e3, p[2] * 1e3]],
        })
        .collect();
    let q0: Vec<f64> = if body.nominal.model().name.starts_with("icub") {
        preset::icub_start(net)
    } else {
        net.limits.iter().map(|l| l.mid()).collect()
    };
    let params = BatchParams {
        relax: RelaxParams::default(),
        points: vec![net.points[0].clone()],
        stiffness: Stiffness::Isotropic(1.0),
        joint_field: JointField::default(),
        restarts: net.random_postures(10, 1),
    };
    let results = reach_all(net, &goals, &q0, &params)?;
    let mut ws = body.workspace();
    let mut x = vec![0.0; 3 * body.truth.n_points()];
    let (mut sq, mut within) = (0.0, 0);
    for (g, r) in goals.iter().zip(&results) {
        body.positions(&mut ws, &r.q, &mut x)?;
        let p = perfect.ideal(&x[..3]);
        let d2: f64 = (0..3).map(|k| (p[k] * 1e3 - g.targets[0][k]).powi(2)).sum();
        sq += d2;
        within += usize::from(d2.sqrt() <= 1.0);
    }
    let n = goals.len().max(1) as f64;
    Ok(((sq / n).sqrt(), within as f64 / n))
}

/// Error curves (mm, log scale) into `dir/file`.
fn plot_series(
    dir: &ReportDir,
    file: &str,
    title: &str,
    x_label: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<()> {
    let named: Vec<(&str, Vec<(f64, f64)>)> = series
        .iter()
        .map(|(n, p)| (n.as_str(), p.clone()))
        .collect();
    plot::lines(
        &dir.path(file),
        title,
        x_label,
        "RMSE against the true body (mm)",
        &named,
        true,
    )
}

/// Run the report into `dir`.
pub fn real_report(
    cfg: &RealReportConfig,
    dir: &ReportDir,
    command: &str,
    log: &mut dyn FnMut(&str),
) -> Result<()> {
    let camera = Camera::load(&cfg.examples.join("camera-2deg-20mm.toml"))?;
    let bodies = [
        ("iCub right arm + torso", "icub-real.toml"),
        ("Panda with a tool", "panda-with-tool.toml"),
    ];
    let mut md = format!(
        "# The body as it really is: learnt from what the robot sees, followed when it changes\n\n\
         Regenerate: `{command}`\n\n\
         Bodies: `{0}/icub-real.toml` and `{0}/panda-with-tool.toml` (a description plus \
         seeded deviations: encoder zero offsets, joint origins mm and tenths of a degree off, an \
         unknown tool). Camera: `{0}/camera-2deg-20mm.toml` (pose 2° and 20 mm off, 2 mm noise \
         per axis, 1 % wrong detections up to 2 m off, 5 % dropped frames). Schemas are \
         kinematic-chain schemas learnt by `bodyschema train --data` defaults (robust loss) from \
         the camera's observations, in the camera's frame. Errors are against the TRUE body as \
         a perfect camera at the real camera's pose sees it, on {1} fresh readings over the whole \
         joint range.\n\n",
        cfg.examples.display(),
        cfg.eval_samples
    );
    md.push_str("## Prediction error against observations seen\n\n| body | description |");
    for n in &cfg.sizes {
        md.push_str(&format!(" {n} obs. |"));
    }
    md.push_str("\n|---|---|");
    md.push_str(&"---|".repeat(cfg.sizes.len()));
    md.push('\n');
    let mut csv = Csv::new(&["body", "observations", "rmse_mm", "max_mm", "fit_s"]);
    let mut curves = Vec::new();
    let mut reach_rows = Vec::new();
    for (label, file) in bodies {
        let body = RealBody::load(&cfg.examples.join(file))?;
        let nominal = evaluate_nominal(&body, &camera, cfg.eval_samples, 9)?;
        md.push_str(&format!("| {label} | {:.1} mm |", nominal.rmse_mm));
        csv.row(&[
            label.into(),
            "description".into(),
            nominal.rmse_mm.to_string(),
            nominal.max_mm.to_string(),
            String::new(),
        ]);
        let mut pts = Vec::new();
        let mut last = None;
        for &n in &cfg.sizes {
            let (schema, secs) = learn(&body, &camera, n, 1)?;
            let e = evaluate(&schema, &body, &camera, cfg.eval_samples, 9)?;
            log(&format!(
                "{label}: {n} observations: {:.3} mm (max {:.2}), fit {secs:.2} s; description {:.1} mm",
                e.rmse_mm, e.max_mm, nominal.rmse_mm
            ));
            md.push_str(&format!(" {:.3} mm |", e.rmse_mm));
            csv.row(&[
                label.into(),
                n.to_string(),
                e.rmse_mm.to_string(),
                e.max_mm.to_string(),
                format!("{secs:.3}"),
            ]);
            pts.push(((n as f64).log10(), e.rmse_mm));
            last = Some(schema);
        }
        md.push('\n');
        curves.push((label.to_string(), pts));
        let learnt = last.expect("a size");
        let (lr, lw) = reach_seen(
            &body,
            &camera,
            &Knowledge::Schema(Box::new(learnt)),
            cfg.targets,
        )?;
        let (nr, nw) = reach_seen(&body, &camera, &Knowledge::Exact, cfg.targets)?;
        log(&format!(
            "{label}: reaching seen targets: learnt {lr:.3} mm ({:.1} % ≤ 1 mm), description {nr:.1} mm",
            100.0 * lw
        ));
        reach_rows.push((label, lr, lw, nr, nw));
    }
    md.push_str(
        "\nStepanova, Pajdla & Hoffmann 2019 (iCub, simulated, no outliers): about 2 mm with 50 \
         poses, 1 mm with 100. ![error against observations](learning_curve.svg)\n",
    );
    plot_series(
        dir,
        "learning_curve.svg",
        "Chain schema from camera observations: whole-range RMSE vs observations",
        "log10(observations)",
        &curves,
    )?;
    md.push_str(&format!(
        "\n## Reaching camera-seen targets with the true body\n\n{} targets: the points of random \
         true postures as a perfect camera sees them; PMP relaxes the body model to each (10 \
         imagined restarts), and the error is where the TRUE hand then is, as seen.\n\n\
         | body | learnt schema (largest set) | ≤ 1 mm | description | ≤ 1 mm |\n|---|---|---|---|---|\n",
        cfg.targets
    ));
    for (label, lr, lw, nr, nw) in &reach_rows {
        md.push_str(&format!(
            "| {label} | **{lr:.3} mm** | {:.1} % | {nr:.1} mm | {:.1} % |\n",
            100.0 * lw,
            100.0 * nw
        ));
    }
    changes(cfg, &camera, dir, &mut md, log)?;
    acting(cfg, &camera, dir, &mut md, log)?;
    dir.write("real_body.csv", &csv.finish())?;
    dir.write("real_body.md", &md)?;
    Ok(())
}

/// The chain schema learnt from 2,000 of `camera`'s observations of `body` (in `ranges` when
/// given), and its filter after the fit.
fn learnt_and_filter(
    body: &RealBody,
    camera: &Camera,
    ranges: Option<Vec<crate::kinematics::Limits>>,
) -> Result<(Schema, ChainAdapter)> {
    crate::tasks::on_real_body::learn_seen(body, camera, 2000, 1, ranges)
}

/// The changes the iCub is followed through: a tool grasped, the forearm bent, an encoder
/// slipped.
const CHANGES: [(&str, crate::tasks::on_real_body::Change); 3] = [
    (
        "a 150 mm tool grasped",
        crate::tasks::on_real_body::Change::Grasp([0.0, 0.0, 150.0]),
    ),
    (
        "the forearm bent 3°",
        crate::tasks::on_real_body::Change::Bend {
            joint: 7,
            axis: [0.0, 1.0, 0.0],
            deg: 3.0,
        },
    ),
    (
        "the elbow encoder slipped 2°",
        crate::tasks::on_real_body::Change::Slip { joint: 6, deg: 2.0 },
    ),
];

/// Changes mid-run on the iCub: a tool grasped, the forearm bent, an encoder slipped.
fn changes(
    cfg: &RealReportConfig,
    camera: &Camera,
    dir: &ReportDir,
    md: &mut String,
    log: &mut dyn FnMut(&str),
) -> Result<()> {
    let body = RealBody::load(&cfg.examples.join("icub-real.toml"))?;
    let (_, adapter) = learnt_and_filter(&body, camera, None)?;
    let check = babble(
        &body.nominal,
        &BabbleParams {
            samples: 200,
            seed: 77,
            ..BabbleParams::default()
        },
    )?;
    md.push_str(&format!(
        "\n## Changes mid-run (iCub, the schema learnt from 2,000 observations, then followed \
         online by `schema::adapt`)\n\n\
         After each change the same camera streams {} observations over the whole joint range; \
         the error is the schema's RMSE on 200 fixed fresh readings over the whole range after \
         each one (so anything lost elsewhere shows).\n\n\
         | change | error at the change | after 10 | after 25 | after 50 | first < 1 mm | at the end | kept as | µs per update (mean) |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        cfg.after_change
    ));
    let mut series = Vec::new();
    let mut csv = Csv::new(&[
        "change",
        "observation",
        "error_mm",
        "accepted",
        "change_detected",
    ]);
    for (k, (name, change)) in CHANGES.iter().enumerate() {
        let mut b = body.clone();
        change.apply(&mut b)?;
        let mut ad = adapter.clone();
        let t0 = Instant::now();
        let t = track(
            &mut ad,
            &b,
            camera,
            cfg.after_change,
            9 + k as u64,
            &check.q,
        )?;
        let wall = t0.elapsed().as_secs_f64();
        let at = |i: usize| t.error_mm.get(i).copied().unwrap_or(f64::NAN);
        let first = t.error_mm.iter().position(|e| *e < 1.0);
        let kept = t.steps.iter().find_map(|s| s.kept);
        log(&format!(
            "{name}: {:.1} mm at the change, {:.2} after 50, first < 1 mm at {first:?}, end {:.3} mm ({wall:.2} s)",
            at(0),
            at(50),
            at(t.error_mm.len() - 1)
        ));
        md.push_str(&format!(
            "| {name} | {:.1} mm | {:.2} | {:.2} | **{:.2}** | {} | {:.3} mm | {} | {:.0} |\n",
            at(0),
            at(10),
            at(25),
            at(50),
            first.map_or("never".to_string(), |i| format!("{i} obs.")),
            at(t.error_mm.len() - 1),
            kept.map_or("-".into(), |k| format!("{k:?}")),
            t.update_us
        ));
        for (i, (e, s)) in t.error_mm.iter().zip(&t.steps).enumerate() {
            csv.row(&[
                (*name).into(),
                i.to_string(),
                e.to_string(),
                (s.accepted as u8).to_string(),
                (s.change as u8).to_string(),
            ]);
        }
        series.push((
            name.to_string(),
            t.error_mm
                .iter()
                .enumerate()
                .map(|(i, e)| (i as f64, *e))
                .collect::<Vec<_>>(),
        ));
    }
    // The same changes over several observation streams: one stream is one draw.
    let streams = cfg.change_streams;
    md.push_str(&format!(
        "\nOver {streams} observation streams per change (seeds 100…), {} observations each:\n\n\
         | change | first < 1 mm, median | worst | streams under 1 mm after 50 | worst at the end |\n\
         |---|---|---|---|---|\n",
        cfg.after_change
    ));
    for (name, change) in &CHANGES {
        let mut firsts = Vec::new();
        let (mut under, mut worst_end) = (0, 0.0f64);
        for seed in 0..streams as u64 {
            let mut b = body.clone();
            change.apply(&mut b)?;
            let mut ad = adapter.clone();
            let t = track(&mut ad, &b, camera, cfg.after_change, 100 + seed, &check.q)?;
            firsts.push(t.error_mm.iter().position(|e| *e < 1.0));
            under += usize::from(t.error_mm.get(50).is_some_and(|e| *e < 1.0));
            worst_end = worst_end.max(t.error_mm.last().copied().unwrap_or(f64::NAN));
        }
        let mut reached: Vec<usize> = firsts.iter().flatten().copied().collect();
        reached.sort_unstable();
        let never = firsts.len() - reached.len();
        let median = firsts.len() / 2;
        let show = |i: Option<&usize>| i.map_or("never".to_string(), |v| format!("{v} obs."));
        log(&format!(
            "{name}: over {streams} streams, under 1 mm after 50 in {under}, {never} never"
        ));
        md.push_str(&format!(
            "| {name} | {} | {} | {under} / {streams} | {worst_end:.2} mm |\n",
            show(reached.get(median)),
            if never > 0 {
                format!("never in {never}")
            } else {
                show(reached.last())
            }
        ));
    }
    md.push_str("\n![error over time across a change](changes.svg)\n");
    plot_series(
        dir,
        "changes.svg",
        "Following the body across a change: whole-range RMSE per observation",
        "observations after the change",
        &series,
    )?;
    dir.write("changes.csv", &csv.finish())?;
    Ok(())
}

/// The tasks on the real iCub, three ways side by side, with the forearm bent 3° half-way.
fn acting(
    cfg: &RealReportConfig,
    camera: &Camera,
    dir: &ReportDir,
    md: &mut String,
    log: &mut dyn FnMut(&str),
) -> Result<()> {
    use crate::tasks::on_real_body::{
        Change, Knower, MidRun, align_run, icub_assembly_run, reach_run,
    };
    let body = RealBody::load(&cfg.examples.join("icub-real.toml"))?;
    let scene = crate::tasks::scene::Scene::builtin(&cfg.icub_scene)?;
    let (schema, adapter) = learnt_and_filter(&body, camera, None)?;
    let bend = Change::Bend {
        joint: 7,
        axis: [0.0, 1.0, 0.0],
        deg: 3.0,
    };
    let ways = || -> Result<Vec<Knower>> {
        Ok(vec![
            Knower::Nominal,
            Knower::Learnt(Box::new(schema.clone())),
            Knower::adapted(schema.clone(), adapter.clone())?,
        ])
    };
    md.push_str(&format!(
        "\n## Acting with a body that is not its description (iCub, `{}`)\n\n\
         Three ways side by side: the description; the chain schema learnt from 2,000 camera \
         observations before the run, kept as it is; and that schema followed online through \
         the run (`tasks::on_real_body`: every look the camera takes at the hand goes to \
         `schema::adapt`). Half-way through each run the forearm bends 3° (the link before the \
         wrist). The camera is the real one (pose 2° and 20 mm off, 2 mm noise; its wrong \
         detections and dropped frames reach the filter but not the task loops). Errors are \
         against the true body.\n\n\
         - reaching: {} camera-seen targets one after the other (Table 3-style; the error is the \
           true hand from the target);\n\
         - alignment (Fig. 8): {} trials of the perception–action loop bringing a fuse held \
           40 mm below the palm over a hole, tolerance 5 mm;\n\
         - assembly: {} random layouts of the built-in scene `{}` (pick, push when needed, \
           insert; success as in `bodyschema task`).\n\n\
         | way | reach RMSE, first half | ≤ 1 mm | reach RMSE after the bend | ≤ 1 mm | alignment success | mean loops | assembly success (first / second half) | looks followed (rejected) |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        cfg.examples.join("icub-real.toml").display(),
        cfg.acting_reaches,
        cfg.acting_aligns,
        cfg.acting_assemblies,
        cfg.icub_scene
    ));
    let mut csv = Csv::new(&["way", "task", "trial", "error_mm", "success"]);
    let mut series = Vec::new();
    let mut failures = Vec::new();
    let mut success = Vec::new();
    for mut k in ways()? {
        let name = k.name();
        let t0 = Instant::now();
        let half = cfg.acting_reaches / 2;
        let reach = reach_run(
            &body,
            camera,
            &mut k,
            cfg.acting_reaches,
            Some(&MidRun {
                at: half,
                change: bend.clone(),
            }),
            31,
        )?;
        let stats = |e: &[f64]| {
            let n = e.len().max(1) as f64;
            (
                (e.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
                e.iter().filter(|v| **v <= 1.0).count() as f64 / n,
            )
        };
        let (r1, w1) = stats(&reach[..half]);
        let (r2, w2) = stats(&reach[half..]);
        // Each task starts from what the schema knew before the run.
        let mut k2 = fresh(&k, &schema, &adapter)?;
        let ah = cfg.acting_aligns / 2;
        let aligns = align_run(
            &body,
            camera,
            &mut k2,
            cfg.acting_aligns,
            Some(&MidRun {
                at: ah,
                change: bend.clone(),
            }),
            -60.0,
            32,
        )?;
        let align_ok =
            aligns.iter().filter(|a| a.error_mm <= 5.0).count() as f64 / aligns.len().max(1) as f64;
        let loops = aligns.iter().map(|a| a.loops as f64).sum::<f64>() / aligns.len().max(1) as f64;
        let mut k3 = fresh(&k, &schema, &adapter)?;
        let sh = cfg.acting_assemblies / 2;
        let runs = icub_assembly_run(
            &body,
            camera,
            &mut k3,
            &scene,
            cfg.acting_assemblies,
            Some(&MidRun {
                at: sh,
                change: bend.clone(),
            }),
            33,
        )?;
        let ok = |o: &crate::tasks::assembly::AssemblyOutcome| o.pick && o.insertion;
        let rate = |r: &[crate::tasks::assembly::AssemblyOutcome]| {
            r.iter().filter(|o| ok(o)).count() as f64 / r.len().max(1) as f64
        };
        let (s1, s2) = (rate(&runs[..sh]), rate(&runs[sh..]));
        failures.push((name, failure_kinds(&runs)));
        let looks = match (&k, &k2, &k3) {
            (
                Knower::Adapted {
                    accepted: a1,
                    rejected: r1,
                    ..
                },
                Knower::Adapted {
                    accepted: a2,
                    rejected: r2,
                    ..
                },
                Knower::Adapted {
                    accepted: a3,
                    rejected: r3,
                    ..
                },
            ) => format!("{} ({})", a1 + a2 + a3 + r1 + r2 + r3, r1 + r2 + r3),
            _ => "-".into(),
        };
        log(&format!(
            "acting, {name}: reach {r1:.3} / {r2:.3} mm; alignment {:.1} %, {loops:.1} loops; assembly {:.1} / {:.1} % ({:.1} s)",
            100.0 * align_ok,
            100.0 * s1,
            100.0 * s2,
            t0.elapsed().as_secs_f64()
        ));
        md.push_str(&format!(
            "| {name} | {r1:.3} mm | {:.1} % | {r2:.3} mm | {:.1} % | {:.1} % | {loops:.1} | {:.1} % / {:.1} % | {looks} |\n",
            100.0 * w1,
            100.0 * w2,
            100.0 * align_ok,
            100.0 * s1,
            100.0 * s2
        ));
        for (i, e) in reach.iter().enumerate() {
            csv.row(&[
                name.into(),
                "reach".into(),
                i.to_string(),
                e.to_string(),
                u8::from(*e <= 1.0).to_string(),
            ]);
        }
        for (i, a) in aligns.iter().enumerate() {
            csv.row(&[
                name.into(),
                "align".into(),
                i.to_string(),
                a.error_mm.to_string(),
                u8::from(a.error_mm <= 5.0).to_string(),
            ]);
        }
        for (i, o) in runs.iter().enumerate() {
            csv.row(&[
                name.into(),
                "assembly".into(),
                i.to_string(),
                o.insertion_error_mm.to_string(),
                u8::from(ok(o)).to_string(),
            ]);
        }
        // Assembly success over the run, in windows of a tenth of it.
        let w = (runs.len() / 10).max(1);
        success.push((
            name.to_string(),
            runs.chunks(w)
                .enumerate()
                .map(|(i, c)| ((i * w + c.len() / 2) as f64, 100.0 * rate(c)))
                .collect::<Vec<_>>(),
        ));
        // The reach error over the run, RMSE over windows of 20.
        series.push((
            name.to_string(),
            reach
                .chunks(20)
                .enumerate()
                .map(|(i, w)| ((i * 20 + w.len() / 2) as f64, stats(w).0.max(1e-3)))
                .collect::<Vec<_>>(),
        ));
    }
    md.push_str("\nWhy assembly trials failed:\n\n");
    for (name, why) in &failures {
        let list: Vec<String> = why.iter().map(|(w, n)| format!("{w}: {n}")).collect();
        md.push_str(&format!(
            "- {name}: {}\n",
            if list.is_empty() {
                "none".to_string()
            } else {
                list.join("; ")
            }
        ));
    }
    md.push_str(
        "\nThe description misses by the body's deviations and the camera's pose error together; \
         the alignment loop corrects what it sees, so it pays in loops, not in success. \
         ![reach error over the run](acting_reach.svg)\n",
    );
    let named: Vec<(&str, Vec<(f64, f64)>)> = success
        .iter()
        .map(|(n, p)| (n.as_str(), p.clone()))
        .collect();
    plot::lines(
        &dir.path("acting_assembly.svg"),
        "iCub fuse-box assembly on the real body, success side by side; forearm bent 3° half-way",
        "trial",
        "success (%, per tenth of the run)",
        &named,
        false,
    )?;
    md.push_str("![assembly success side by side](acting_assembly.svg)\n");
    plot_series(
        dir,
        "acting_reach.svg",
        "Reaching camera-seen targets on the real iCub; forearm bent 3° half-way",
        "reach",
        &series,
    )?;
    pair_acting(cfg, camera, md, &mut csv, log)?;
    dir.write("acting.csv", &csv.finish())?;
    Ok(())
}

/// The two-arm Staubli cell on real arms, three ways, an elbow encoder slipping 2° half-way.
fn pair_acting(
    cfg: &RealReportConfig,
    camera: &Camera,
    md: &mut String,
    csv: &mut Csv,
    log: &mut dyn FnMut(&str),
) -> Result<()> {
    use crate::tasks::on_real_body::{Change, Knower, MidRun, pair_assembly_run};
    let file = cfg.examples.join("staubli-tx90l-real.toml");
    let body = RealBody::load(&file)?;
    let scene = crate::tasks::scene::Scene::builtin("staubli-fuse-box")?;
    let ranges = crate::tasks::on_real_body::pair_cell_ranges()?;
    let (schema, adapter) = learnt_and_filter(&body, camera, Some(ranges.clone()))?;
    // The pusher's schema: the camera's view of it, in its own base frame.
    let pusher_camera = crate::tasks::on_real_body::camera_of_pusher(camera, &scene)?;
    let (pusher_schema, pusher_adapter) = crate::tasks::on_real_body::learn_seen(
        &body,
        &pusher_camera,
        2000,
        2,
        Some(ranges.clone()),
    )?;
    let slip = MidRun {
        at: cfg.acting_pair_assemblies / 2,
        change: Change::Slip { joint: 2, deg: 2.0 },
    };
    let mut slipped = body.clone();
    slip.change.apply(&mut slipped)?;
    // Each arm's schema at the end against the slipped arms, in the cell's ranges.
    let end_error = |k: &Knower, cam: &Camera| -> Result<String> {
        Ok(match k.knowledge() {
            Knowledge::Schema(s) => format!(
                "{:.2} mm",
                crate::observe::evaluate_in(&s, &slipped, cam, 2000, 9, Some(ranges.clone()))?
                    .rmse_mm
            ),
            _ => "-".into(),
        })
    };
    md.push_str(&format!(
        "\n### The two-arm Staubli cell on real arms (`{}`)\n\n\
         Both TX90L arms are that body (encoder offsets, joint origins off), driven by one links \
         schema (elbow, wrist, tcp) as the cell's imagination needs, learnt from 2,000 camera \
         observations in the cell's joint ranges, in the camera's frame for the inserter and in \
         its own base frame for the pusher (the camera's view of it, moved by its known base). \
         Half-way the elbow encoders slip 2°. {} random layouts of the built-in scene \
         `staubli-fuse-box` per way; a followed schema learns from the camera's looks at its \
         arm's links along every motion the arm ran (ten postures per motion, and each loop of \
         the TCP–fuse loops). The last two columns are each arm's \
         schema at the end of the run against the slipped arms (RMSE over the three points, \
         2,000 readings in the cell's ranges).\n\n\
         | way | success, first half | second half | pick | insertion | collisions | why the others failed | inserter's schema at the end | pusher's |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        file.display(),
        cfg.acting_pair_assemblies
    ));
    let half = cfg.acting_pair_assemblies / 2;
    for mut k in [
        Knower::Nominal,
        Knower::Learnt(Box::new(schema.clone())),
        Knower::adapted(schema.clone(), adapter.clone())?,
    ] {
        let name = k.name();
        let mut pusher = match k {
            Knower::Nominal => Knower::Nominal,
            Knower::Learnt(_) => Knower::Learnt(Box::new(pusher_schema.clone())),
            Knower::Adapted { .. } => {
                Knower::adapted(pusher_schema.clone(), pusher_adapter.clone())?
            }
        };
        let runs = pair_assembly_run(
            &body,
            camera,
            &mut k,
            &mut pusher,
            &scene,
            &ranges,
            cfg.acting_pair_assemblies,
            Some(&slip),
            41,
        )?;
        let ok = |o: &crate::tasks::assembly::AssemblyOutcome| o.pick && o.insertion;
        let rate =
            |r: &[crate::tasks::assembly::AssemblyOutcome],
             f: &dyn Fn(&crate::tasks::assembly::AssemblyOutcome) -> bool| {
                r.iter().filter(|o| f(o)).count() as f64 / r.len().max(1) as f64
            };
        let collided = runs
            .iter()
            .filter(|o| o.arms.as_ref().is_some_and(|a| a.collided()))
            .count();
        let why: Vec<String> = failure_kinds(&runs)
            .iter()
            .map(|(w, n)| format!("{w}: {n}"))
            .collect();
        let (s1, s2) = (rate(&runs[..half], &ok), rate(&runs[half..], &ok));
        log(&format!(
            "acting, Staubli pair, {name}: {:.1} / {:.1} %, {collided} collisions",
            100.0 * s1,
            100.0 * s2
        ));
        let (ins_end, pus_end) = (end_error(&k, camera)?, end_error(&pusher, &pusher_camera)?);
        log(&format!(
            "acting, Staubli pair, {name}: schemas at the end {ins_end} / {pus_end}"
        ));
        md.push_str(&format!(
            "| {name} | {:.1} % | {:.1} % | {:.1} % | {:.1} % | {collided} | {} | {ins_end} | {pus_end} |\n",
            100.0 * s1,
            100.0 * s2,
            100.0 * rate(&runs, &|o| o.pick),
            100.0 * rate(&runs, &|o| o.insertion),
            if why.is_empty() {
                "-".to_string()
            } else {
                why.join("; ")
            }
        ));
        for (i, o) in runs.iter().enumerate() {
            csv.row(&[
                name.into(),
                "pair assembly".into(),
                i.to_string(),
                o.insertion_error_mm.to_string(),
                u8::from(ok(o)).to_string(),
            ]);
        }
    }
    Ok(())
}

/// How many trials failed at each stage.
fn failure_kinds(
    runs: &[crate::tasks::assembly::AssemblyOutcome],
) -> std::collections::BTreeMap<String, usize> {
    let mut why = std::collections::BTreeMap::new();
    for o in runs.iter().filter(|o| !(o.pick && o.insertion)) {
        let stage = o
            .failure
            .as_ref()
            .map_or("unknown".to_string(), |f| f.stage.to_string());
        *why.entry(stage).or_default() += 1;
    }
    why
}

/// `k`'s way as it was before the run.
fn fresh(
    k: &crate::tasks::on_real_body::Knower,
    schema: &Schema,
    adapter: &ChainAdapter,
) -> Result<crate::tasks::on_real_body::Knower> {
    use crate::tasks::on_real_body::Knower;
    Ok(match k {
        Knower::Nominal => Knower::Nominal,
        Knower::Learnt(_) => Knower::Learnt(Box::new(schema.clone())),
        Knower::Adapted { .. } => Knower::adapted(schema.clone(), adapter.clone())?,
    })
}
