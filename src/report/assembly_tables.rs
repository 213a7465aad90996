//! The kinematic fuse-box assembly's reports ([`crate::tasks::experiments::assembly`]): the
//! success table beside the paper's, the per-trial CSV, the first trial's hand paths, and
//! success against perception noise.

use super::{Csv, ReportDir, plot};
use crate::error::Result;
use crate::tasks::assembly::{Trial, Workcell};
use crate::tasks::experiments::assembly::{AssemblyRun, AssemblySummary, NoiseRow};
use crate::tasks::scene::Scene;

const ASSEMBLY_CSV_HEADER: &str = "trial,fuse_x_mm,fuse_y_mm,box_x_mm,box_y_mm,pick,pushed,push_mm,\
insertion,grasp_error_mm,insertion_error_mm,align_loops,schedule,arms_predicted_mm,\
arms_executed_mm,failure\n";

fn assembly_csv_row(t: &Trial) -> String {
    let (sc, o) = (&t.scene, &t.outcome);
    let a = o.arms.as_ref();
    let opt = |f: &dyn Fn(&crate::tasks::assembly::pair::ArmsOutcome) -> String| {
        a.map(f).unwrap_or_default()
    };
    [
        t.index.to_string(),
        format!("{:.1}", sc.fuse.position_mm[0]),
        format!("{:.1}", sc.fuse.position_mm[1]),
        format!("{:.1}", sc.fuse_box.position_mm[0]),
        format!("{:.1}", sc.fuse_box.position_mm[1]),
        o.pick.to_string(),
        o.pushed.to_string(),
        format!("{:.1}", o.push_mm),
        o.insertion.to_string(),
        format!("{:.2}", o.grasp_error_mm),
        format!("{:.2}", o.insertion_error_mm),
        o.align_loops.to_string(),
        opt(&|a| a.schedule.label().to_string()),
        opt(&|a| format!("{:.1}", a.predicted_mm)),
        opt(&|a| format!("{:.1}", a.executed_mm)),
        o.failure
            .as_ref()
            .map_or(String::new(), |f| f.to_string().replace(',', ";")),
    ]
    .join(",")
        + "\n"
}

/// assembly.csv, one row per trial written as the trial ends, committed at the end.
pub struct AssemblyCsv(crate::io::AtomicWriter);

impl AssemblyCsv {
    /// Opens `dir`/assembly.csv and writes its header.
    pub fn create(dir: &ReportDir) -> Result<AssemblyCsv> {
        let mut w = crate::io::AtomicWriter::create(&dir.path("assembly.csv"))?;
        w.write(ASSEMBLY_CSV_HEADER.as_bytes())?;
        Ok(AssemblyCsv(w))
    }
    /// Writes trial `t`'s row.
    pub fn add(&mut self, t: &Trial) -> Result<()> {
        self.0.write(assembly_csv_row(t).as_bytes())
    }
    /// Puts the file in place.
    pub fn commit(self) -> Result<()> {
        self.0.commit()
    }
}

/// The paper's success rates for a cell (pick, insertion, overall, %) and what they were
/// measured on.
fn paper_assembly(cell: &Workcell) -> ([u32; 3], &'static str) {
    match cell {
        Workcell::Icub(_) => ([70, 70, 60], "real iCub, real vision"),
        Workcell::Pair(_) => ([81, 98, 95], "two real Staubli arms, real vision"),
    }
}

/// The first trial's hand paths, top view.
fn trial0_plot(first: &Trial, dir: &ReportDir) -> Result<()> {
    let (sc, o) = (&first.scene, &first.outcome);
    let sets: Vec<(&str, Vec<(f64, f64)>)> = o
        .steps
        .iter()
        .map(|st| {
            (
                st.name.as_str(),
                st.palm_path.iter().map(|p| (p[0], p[1])).collect(),
            )
        })
        .collect();
    let h = sc.hole();
    let f = sc.fuse_center();
    plot::scatter(
        &dir.path("assembly-trial0.svg"),
        "Assembly, trial 0: true hand (and fuse) paths, top view",
        "x (mm)",
        "y (mm)",
        &[
            ("fuse (start)", vec![(f[0], f[1])]),
            ("hole (start)", vec![(h[0], h[1])]),
        ],
        &sets,
    )
}

/// What the cell does, in words.
fn story(scene: &Scene, cell: &Workcell) -> String {
    match cell {
        Workcell::Icub(_) => "The iCub (shipped right arm + torso schema; the left arm by the \
             mirror rule) picks a fuse, pushes the fuse box with the left hand when imagination \
             says the right hand cannot reach it, carries the fuse over the box on a bump path, \
             aligns it with the perception loop and inserts it."
            .to_string(),
        Workcell::Pair(c) => format!(
            "Two Staubli TX90L arms (one shipped links schema: elbow, wrist, TCP), the pusher's \
             base at {:?} mm in the inserter's frame, both grippers kept pointing down (a wrist \
             attractor {:.0} mm above the TCP goal; reached = TCP within 1 mm in the schema and \
             tilt ≤ {} deg). The inserter picks the fuse with the TCP–fuse loop; when imagination \
             says it cannot bring it over the seen hole, the pusher pushes the box toward it by \
             the smallest shift imagination accepts, scheduled against the pick from both arms' \
             anticipated links (together when they keep the {:.1} mm safety margin, twice the \
             schema's largest link error along 40 calibration reaches plus what perception \
             corrects during the motion: the eye's bias and 3σ of its noise; else one after the \
             other). Then the inserter carries the fuse over the box on a bump path, aligns it \
             with the perception loop and inserts it.",
            scene.pusher.as_ref().map(|p| p.base_mm).unwrap_or_default(),
            c.upright.height_mm,
            crate::tasks::assembly::pair::UPRIGHT_TILT_DEG,
            c.safety_mm
        ),
    }
}

/// The paragraphs after the table: imagination's predictions, the torso, the arms, failures.
fn assembly_notes(s: &AssemblySummary) -> String {
    let mut md = format!(
        "Imagination (the whole plan decided on the schema from one look, before anything \
         moves: reach above the fuse, the push and the other arm for it, the path over the box) \
         predicted success in {:.1} % of the trials and agreed with the executed outcome in \
         {:.1} %.\n\n",
        100.0 * s.predicted,
        100.0 * s.agreement
    );
    if s.torso_recruited > 0.0 {
        md += &format!(
            "The left arm recruited the torso for its push (the arm alone, the torso frozen where \
             the right arm held it, could not reach) in {:.1} % of the trials.\n\n",
            100.0 * s.torso_recruited
        );
    }
    if let Some(a) = &s.arms {
        md += &format!(
            "The arms: schedules {}; executed collisions **{}**; smallest executed clearance \
             {:.1} mm (imagined {:.1} mm); pick and push would have collided run together in {} \
             trials, of which imagination missed **{}**.\n\n",
            super::act_tables::counts(&a.schedules),
            a.collisions,
            a.min_executed_mm,
            a.min_predicted_mm,
            a.together_collisions,
            a.missed
        );
    }
    if !s.failures.is_empty() {
        md += "Failures:\n\n";
        for (k, c) in &s.failures {
            md += &format!("- {k}: {c}\n");
        }
    }
    md
}

/// The assembly's table, beside the paper's, and the first trial's hand paths (assembly.csv
/// is [`AssemblyCsv`]'s).
pub fn write_assembly(
    scene: &Scene,
    cell: &Workcell,
    run: &AssemblyRun,
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    let (s, params) = (&run.summary, cell.params());
    if let Some(first) = &run.first {
        trial0_plot(first, dir)?;
    }
    let p = &scene.perception;
    let (paper, paper_on) = paper_assembly(cell);
    let mut md = format!(
        "# The fuse-box assembly: {}\n\nCommand: `{command}`\n\n{} Perception: shared bias \
         {} mm (gradient {} mm/mm), independent noise {} mm per axis; {} trials{}.\n\n\
         Success criteria: pick — the true hand point (palm / TCP) within {} mm of the grasp \
         point of the true fuse; insertion — the true fuse's axis within the hole's clearance \
         ({:.1} mm) of the true hole's centre.\n\n\
         | | pick | insertion | overall | box pushed | mean align loops | mean grasp error | mean insertion error |\n\
         |---|---|---|---|---|---|---|---|\n\
         | ours (simulated perception) | **{:.1} %** | **{:.1} %** | **{:.1} %** | {:.1} % | {:.2} | {:.2} mm | {:.2} mm |\n\
         | paper ({paper_on}) | {} % | {} % | {} % | | | | |\n\n",
        scene.name,
        story(scene, cell),
        p.bias_mm,
        p.bias_gradient,
        p.noise_mm,
        s.trials,
        if run.random {
            " over random layouts of the scene's ranges"
        } else {
            " on the scene as written"
        },
        params.grasp_tolerance_mm,
        0.5 * (scene.fuse_box.hole_diameter_mm - scene.fuse.diameter_mm),
        100.0 * s.pick,
        100.0 * s.insertion,
        100.0 * s.overall,
        100.0 * s.pushed,
        s.mean_align_loops,
        s.mean_grasp_error_mm,
        s.mean_insertion_error_mm,
        paper[0],
        paper[1],
        paper[2],
    );
    md += &assembly_notes(s);
    dir.write("assembly.md", &md)?;
    Ok(())
}

/// Success against independent perception noise: assembly-noise.{md,csv,svg}.
pub fn write_noise_curve(
    scene: &Scene,
    cell: &Workcell,
    trials: usize,
    rows: &[NoiseRow],
    dir: &ReportDir,
    command: &str,
) -> Result<()> {
    let mut csv = Csv::new(&["noise_mm", "pick", "insertion", "overall"]);
    for r in rows {
        csv.row(&[
            format!("{}", r.noise_mm),
            format!("{:.4}", r.pick),
            format!("{:.4}", r.insertion),
            format!("{:.4}", r.overall),
        ]);
    }
    dir.write("assembly-noise.csv", &csv.finish())?;
    let series = |f: &dyn Fn(&NoiseRow) -> f64| -> Vec<(f64, f64)> {
        rows.iter().map(|r| (r.noise_mm, 100.0 * f(r))).collect()
    };
    plot::lines(
        &dir.path("assembly-noise.svg"),
        &format!(
            "{}: success against perception noise (bias {} mm)",
            scene.name, scene.perception.bias_mm
        ),
        "independent noise per axis (mm)",
        "success (%)",
        &[
            ("pick", series(&|r| r.pick)),
            ("insertion", series(&|r| r.insertion)),
            ("overall", series(&|r| r.overall)),
        ],
        false,
    )?;
    let (paper, paper_on) = paper_assembly(cell);
    let mut md = format!(
        "# Assembly success against perception noise: {}\n\nCommand: `{command}`\n\n\
         {trials} random layouts per level; shared bias {} mm (gradient {} mm/mm); the \
         independent noise per axis varies. Paper ({paper_on}): {} / {} / {} %.\n\n\
         | noise (mm) | pick | insertion | overall |\n|---|---|---|---|\n",
        scene.name,
        scene.perception.bias_mm,
        scene.perception.bias_gradient,
        paper[0],
        paper[1],
        paper[2]
    );
    for r in rows {
        md += &format!(
            "| {} | {:.1} % | {:.1} % | {:.1} % |\n",
            r.noise_mm,
            100.0 * r.pick,
            100.0 * r.insertion,
            100.0 * r.overall
        );
    }
    dir.write("assembly-noise.md", &md)?;
    Ok(())
}
