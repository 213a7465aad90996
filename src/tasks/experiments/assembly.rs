//! The kinematic fuse-box assembly over random layouts of a scene, on the iCub or the two-arm
//! cell ([`crate::tasks::assembly::run_trials`]): success rates, and success against perception
//! noise.

use crate::error::Result;
use crate::tasks::assembly::{self, Stage, Trial, Workcell};
use crate::tasks::scene::Scene;

/// Success rates of the assembly over random layouts of a scene.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AssemblySummary {
    /// Name of the scene.
    pub scene: String,
    /// Trials run.
    pub trials: usize,
    /// Share of trials whose pick succeeded, 0–1.
    pub pick: f64,
    /// Share of trials whose insertion succeeded, 0–1.
    pub insertion: f64,
    /// Share of trials whose pick and insertion both succeeded, 0–1.
    pub overall: f64,
    /// Share of trials in which the box was pushed, 0–1.
    pub pushed: f64,
    /// Alignment loops per trial, averaged over the trials.
    pub mean_align_loops: f64,
    /// True hand point's distance from the grasp point at the grasp, averaged over the trials
    /// that got to the grasp (mm).
    pub mean_grasp_error_mm: f64,
    /// True fuse axis's horizontal distance from the hole's centre at the end, averaged over
    /// the trials that got to the insertion (mm).
    pub mean_insertion_error_mm: f64,
    /// Imagination's plan (one look, no motion) predicted success.
    pub predicted: f64,
    /// Imagination's prediction agreed with the executed outcome.
    pub agreement: f64,
    /// Failure reasons and their counts.
    pub failures: Vec<(Stage, usize)>,
    /// Two-arm cells: the arms' figures.
    pub arms: Option<ArmsSummary>,
    /// The iCub: pushes the left arm made with the torso recruited (the arm alone could not).
    pub torso_recruited: f64,
}

/// What the two arms of an industrial cell did to each other over the trials.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ArmsSummary {
    /// The cell's safety margin between the two arms' anticipated links (mm).
    pub safety_mm: f64,
    /// Schedules kept for pick and push, and their counts.
    pub schedules: Vec<(String, usize)>,
    /// Trials where the executed motions (true bodies, kept schedule) collided.
    pub collisions: usize,
    /// Smallest executed clearance over all trials (mm).
    pub min_executed_mm: f64,
    /// Smallest imagined clearance under the kept schedule over all trials (mm).
    pub min_predicted_mm: f64,
    /// Trials where pick and push would have collided had they run together (true bodies).
    pub together_collisions: usize,
    /// Of those, how many imagination did not predict (it would have run them together).
    pub missed: usize,
}

/// Counts and sums over the trials as they stream past, for [`AssemblySummary`].
#[derive(Default)]
struct AssemblyTally {
    n: usize,
    pick: usize,
    insertion: usize,
    overall: usize,
    pushed: usize,
    torso: usize,
    predicted: usize,
    agree: usize,
    /// (sum, count) over finite values.
    align_loops: (f64, usize),
    grasp_mm: (f64, usize),
    insertion_mm: (f64, usize),
    failures: std::collections::BTreeMap<Stage, usize>,
    arms: Option<ArmsSummary>,
    schedules: std::collections::BTreeMap<String, usize>,
}

impl AssemblyTally {
    fn add(&mut self, t: &Trial) {
        let (o, p) = (&t.outcome, &t.plan);
        let count = |c: &mut usize, yes: bool| *c += yes as usize;
        let mean = |m: &mut (f64, usize), v: f64| {
            if v.is_finite() {
                m.0 += v;
                m.1 += 1;
            }
        };
        self.n += 1;
        count(&mut self.pick, o.pick);
        count(&mut self.insertion, o.insertion);
        count(&mut self.overall, o.pick && o.insertion);
        count(&mut self.pushed, o.pushed);
        count(&mut self.torso, o.torso_recruited);
        count(&mut self.predicted, p.feasible);
        count(&mut self.agree, p.feasible == (o.pick && o.insertion));
        mean(&mut self.align_loops, o.align_loops as f64);
        mean(&mut self.grasp_mm, o.grasp_error_mm);
        mean(&mut self.insertion_mm, o.insertion_error_mm);
        if let Some(f) = &o.failure {
            *self.failures.entry(f.stage).or_default() += 1;
        }
        if let Some(a) = &o.arms {
            use crate::tasks::assembly::pair::Schedule;
            let together = a.schedule != Schedule::InserterAlone && a.executed_together_mm < 0.0;
            *self
                .schedules
                .entry(a.schedule.label().to_string())
                .or_default() += 1;
            let s = self.arms.get_or_insert(ArmsSummary {
                safety_mm: a.safety_mm,
                schedules: Vec::new(),
                collisions: 0,
                min_executed_mm: f64::INFINITY,
                min_predicted_mm: f64::INFINITY,
                together_collisions: 0,
                missed: 0,
            });
            count(&mut s.collisions, a.collided());
            s.min_executed_mm = s.min_executed_mm.min(a.executed_mm);
            s.min_predicted_mm = s.min_predicted_mm.min(a.predicted_mm);
            count(&mut s.together_collisions, together);
            count(&mut s.missed, together && a.schedule == Schedule::Together);
        }
    }

    fn summary(self, scene: &str, trials: usize) -> AssemblySummary {
        let n = trials.max(1) as f64;
        let rate = |c: usize| c as f64 / n;
        let mean = |m: (f64, usize)| m.0 / m.1.max(1) as f64;
        AssemblySummary {
            scene: scene.to_string(),
            trials,
            pick: rate(self.pick),
            insertion: rate(self.insertion),
            overall: rate(self.overall),
            pushed: rate(self.pushed),
            mean_align_loops: mean(self.align_loops),
            mean_grasp_error_mm: mean(self.grasp_mm),
            mean_insertion_error_mm: mean(self.insertion_mm),
            predicted: rate(self.predicted),
            agreement: rate(self.agree),
            failures: self.failures.into_iter().collect(),
            arms: self.arms.map(|mut a| {
                a.schedules = self.schedules.into_iter().collect();
                a
            }),
            torso_recruited: rate(self.torso),
        }
    }
}

/// The assembly's figures over its trials and the first trial kept whole.
pub struct AssemblyRun {
    /// The success rates.
    pub summary: AssemblySummary,
    /// The first trial.
    pub first: Option<Trial>,
    /// The layouts were drawn at random from the scene's ranges (else the scene as written).
    pub random: bool,
}

/// Runs the assembly `trials` times (random layouts of `scene` when it has layout ranges and
/// `trials` > 1, else the scene as written); each trial goes to `each` as its batch ends (only
/// the first is kept whole), `done` is called as each trial ends.
pub fn assembly(
    scene: &Scene,
    cell: &Workcell,
    trials: usize,
    seed: u64,
    each: &mut dyn FnMut(&Trial) -> Result<()>,
    done: &(dyn Fn() + Sync),
) -> Result<AssemblyRun> {
    let params = cell.params();
    let random = trials > 1 && scene.layouts.is_some();
    let mut tally = AssemblyTally::default();
    let mut first: Option<Trial> = None;
    assembly::run_trials(
        scene,
        cell,
        &params,
        trials,
        seed,
        &mut |t| {
            tally.add(&t);
            each(&t)?;
            if first.is_none() {
                first = Some(t);
            }
            Ok(())
        },
        done,
    )?;
    Ok(AssemblyRun {
        summary: tally.summary(&scene.name, trials),
        first,
        random,
    })
}

/// One noise level of the success curve.
#[derive(Debug, Clone, serde::Serialize)]
pub struct NoiseRow {
    /// Standard deviation of the independent perception noise per axis (mm).
    pub noise_mm: f64,
    /// Share of this level's trials whose pick succeeded, 0–1.
    pub pick: f64,
    /// Share of this level's trials whose insertion succeeded, 0–1.
    pub insertion: f64,
    /// Share of this level's trials whose pick and insertion both succeeded, 0–1.
    pub overall: f64,
}

/// Success against independent perception noise (the scene's shared bias kept): `trials`
/// random layouts per level.
pub fn assembly_noise_curve(
    scene: &Scene,
    cell: &Workcell,
    noise_mm: &[f64],
    trials: usize,
    seed: u64,
) -> Result<Vec<NoiseRow>> {
    let mut rows = Vec::new();
    for &noise in noise_mm {
        let mut s = scene.clone();
        s.perception.noise_mm = noise;
        s.perception.validate()?;
        let t = assembly(&s, cell, trials, seed, &mut |_| Ok(()), &|| {})?.summary;
        rows.push(NoiseRow {
            noise_mm: noise,
            pick: t.pick,
            insertion: t.insertion,
            overall: t.overall,
        });
    }
    Ok(rows)
}
