//! The body as it really is: schemas learnt from what a camera sees of a perturbed body,
//! against the description; reaching camera-seen targets; following changes online; the tasks
//! on the real iCub and the two-arm Staubli cell, three ways. Every error is against the TRUE,
//! perturbed body as a perfect camera at the real camera's pose would see it.

use std::time::Instant;

use super::Progress;
use crate::babble::{BabbleParams, babble};
use crate::error::Result;
use crate::observe::camera::Camera;
use crate::observe::real_body::RealBody;
use crate::observe::{Tracked, babble_seen, evaluate, evaluate_nominal, track};
use crate::pmp::batch::{Goal, reach_all};
use crate::pmp::preset::{self, Knowledge};
use crate::schema::Schema;
use crate::schema::adapt::ChainAdapter;
use crate::schema::eval::ErrorStats;
use crate::schema::fit::chain_schema_of;
use crate::tasks::assembly::AssemblyOutcome;
use crate::tasks::on_real_body::{AlignTrial, Change, Knower, MidRun};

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

/// The bodies of the learning curve: their label and file under the examples.
pub const BODIES: [(&str, &str); 2] = [
    ("iCub right arm + torso", "icub-real.toml"),
    ("Panda with a tool", "panda-with-tool.toml"),
];

/// One body's learning curve and reaches.
pub struct BodyCurve {
    /// The body's label.
    pub label: &'static str,
    /// The description's error.
    pub nominal: ErrorStats,
    /// Per observation count: the count, the learnt schema's error, its fit's wall time (s).
    pub fits: Vec<(usize, ErrorStats, f64)>,
    /// Reaching seen targets: the learnt schema's RMSE (mm) and share within 1 mm, then the
    /// description's.
    pub reach: (f64, f64, f64, f64),
}

/// One change followed online from one stream.
pub struct ChangeRun {
    /// The change.
    pub name: &'static str,
    /// The follower's errors after each observation.
    pub tracked: Tracked,
}

/// One change over several streams.
pub struct ChangeStreams {
    /// The change.
    pub name: &'static str,
    /// Per stream, the first observation under 1 mm.
    pub firsts: Vec<Option<usize>>,
    /// Streams under 1 mm after 50 observations.
    pub under: usize,
    /// Largest error at the end over the streams (mm).
    pub worst_end: f64,
}

/// One way's runs on the real iCub.
pub struct WayRun {
    /// The way (description, learnt, followed).
    pub name: &'static str,
    /// Each reach's true error (mm).
    pub reach: Vec<f64>,
    /// Each alignment trial.
    pub aligns: Vec<AlignTrial>,
    /// Each assembly trial.
    pub assemblies: Vec<AssemblyOutcome>,
    /// A followed schema: the looks it took over the three runs, and how many it rejected.
    pub looks: Option<(usize, usize)>,
}

/// One way's runs in the two-arm Staubli cell.
pub struct PairWayRun {
    /// The way.
    pub name: &'static str,
    /// Each assembly trial.
    pub runs: Vec<AssemblyOutcome>,
    /// Each arm's schema at the end against the slipped arms (RMSE mm; none for the
    /// description): the inserter's, the pusher's.
    pub end_mm: (Option<f64>, Option<f64>),
}

/// Everything the real-body report shows.
pub struct RealResults {
    /// The learning curves and reaches per body.
    pub bodies: Vec<BodyCurve>,
    /// The changes mid-run, one stream each.
    pub changes: Vec<ChangeRun>,
    /// The same changes over several streams.
    pub streams: Vec<ChangeStreams>,
    /// The tasks on the real iCub, per way.
    pub acting: Vec<WayRun>,
    /// The two-arm cell, per way.
    pub pair: Vec<PairWayRun>,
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
    let (q0, params) = crate::tasks::on_real_body::seen_reach(body, net);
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

/// A body's learning curve and its reaches with the largest set's schema.
fn body_curve(
    cfg: &RealReportConfig,
    camera: &Camera,
    label: &'static str,
    file: &str,
    log: Progress,
) -> Result<BodyCurve> {
    let body = RealBody::load(&cfg.examples.join(file))?;
    let nominal = evaluate_nominal(&body, camera, cfg.eval_samples, 9)?;
    let mut fits = Vec::new();
    let mut last = None;
    for &n in &cfg.sizes {
        let (schema, secs) = learn(&body, camera, n, 1)?;
        let e = evaluate(&schema, &body, camera, cfg.eval_samples, 9)?;
        log(&format!(
            "{label}: {n} observations: {:.3} mm (max {:.2}), fit {secs:.2} s; description {:.1} mm",
            e.rmse_mm, e.max_mm, nominal.rmse_mm
        ));
        fits.push((n, e, secs));
        last = Some(schema);
    }
    let learnt = last.ok_or_else(|| crate::Error::Invalid("no observation count".into()))?;
    let (lr, lw) = reach_seen(
        &body,
        camera,
        &Knowledge::Schema(Box::new(learnt)),
        cfg.targets,
    )?;
    let (nr, nw) = reach_seen(&body, camera, &Knowledge::Exact, cfg.targets)?;
    log(&format!(
        "{label}: reaching seen targets: learnt {lr:.3} mm ({:.1} % ≤ 1 mm), description {nr:.1} mm",
        100.0 * lw
    ));
    Ok(BodyCurve {
        label,
        nominal,
        fits,
        reach: (lr, lw, nr, nw),
    })
}

/// The report's experiments: the camera of `cfg.examples`, the bodies' learning curves and
/// reaches, the changes, and the tasks three ways.
pub fn real_body(cfg: &RealReportConfig, log: Progress) -> Result<RealResults> {
    let camera = Camera::load(&cfg.examples.join("camera-2deg-20mm.toml"))?;
    let mut bodies = Vec::new();
    for (label, file) in BODIES {
        bodies.push(body_curve(cfg, &camera, label, file, log)?);
    }
    let (changes, streams) = changes(cfg, &camera, log)?;
    let acting = acting(cfg, &camera, log)?;
    let pair = pair_acting(cfg, &camera, log)?;
    Ok(RealResults {
        bodies,
        changes,
        streams,
        acting,
        pair,
    })
}

/// The changes the iCub is followed through: a tool grasped, the forearm bent, an encoder
/// slipped.
pub const CHANGES: [(&str, Change); 3] = [
    ("a 150 mm tool grasped", Change::Grasp([0.0, 0.0, 150.0])),
    (
        "the forearm bent 3°",
        Change::Bend {
            joint: 7,
            axis: [0.0, 1.0, 0.0],
            deg: 3.0,
        },
    ),
    (
        "the elbow encoder slipped 2°",
        Change::Slip { joint: 6, deg: 2.0 },
    ),
];

/// Fixed fresh postures the follower is judged on after each observation.
pub const CHECK_POSTURES: usize = 200;

/// Changes mid-run on the iCub, each followed from one stream and then over several.
fn changes(
    cfg: &RealReportConfig,
    camera: &Camera,
    log: Progress,
) -> Result<(Vec<ChangeRun>, Vec<ChangeStreams>)> {
    let body = RealBody::load(&cfg.examples.join("icub-real.toml"))?;
    let (_, adapter) = crate::tasks::on_real_body::learn_seen(&body, camera, 2000, 1, None)?;
    let check = babble(
        &body.nominal,
        &BabbleParams {
            samples: CHECK_POSTURES,
            seed: 77,
            ..BabbleParams::default()
        },
    )?;
    let follow = |change: &Change, seed: u64| -> Result<Tracked> {
        let mut b = body.clone();
        change.apply(&mut b)?;
        let mut ad = adapter.clone();
        track(&mut ad, &b, camera, cfg.after_change, seed, &check.q)
    };
    let mut runs = Vec::new();
    for (k, (name, change)) in CHANGES.iter().enumerate() {
        let t0 = Instant::now();
        let t = follow(change, 9 + k as u64)?;
        let wall = t0.elapsed().as_secs_f64();
        let at = |i: usize| t.error_mm.get(i).copied().unwrap_or(f64::NAN);
        let first = t.error_mm.iter().position(|e| *e < 1.0);
        log(&format!(
            "{name}: {:.1} mm at the change, {:.2} after 50, first < 1 mm at {first:?}, end {:.3} mm ({wall:.2} s)",
            at(0),
            at(50),
            at(t.error_mm.len() - 1)
        ));
        runs.push(ChangeRun { name, tracked: t });
    }
    // The same changes over several observation streams: one stream is one draw.
    let streams = cfg.change_streams;
    let mut all = Vec::new();
    for (name, change) in &CHANGES {
        let mut firsts = Vec::new();
        let (mut under, mut worst_end) = (0, 0.0f64);
        for seed in 0..streams as u64 {
            let t = follow(change, 100 + seed)?;
            firsts.push(t.error_mm.iter().position(|e| *e < 1.0));
            under += usize::from(t.error_mm.get(50).is_some_and(|e| *e < 1.0));
            worst_end = worst_end.max(t.error_mm.last().copied().unwrap_or(f64::NAN));
        }
        let never = firsts.iter().filter(|f| f.is_none()).count();
        log(&format!(
            "{name}: over {streams} streams, under 1 mm after 50 in {under}, {never} never"
        ));
        all.push(ChangeStreams {
            name,
            firsts,
            under,
            worst_end,
        });
    }
    Ok((runs, all))
}

/// `k`'s way as it was before the run.
fn fresh(k: &Knower, schema: &Schema, adapter: &ChainAdapter) -> Result<Knower> {
    Ok(match k {
        Knower::Nominal => Knower::Nominal,
        Knower::Learnt(_) => Knower::Learnt(Box::new(schema.clone())),
        Knower::Adapted { .. } => Knower::adapted(schema.clone(), adapter.clone())?,
    })
}

/// A followed schema's looks over `ks`' runs, and how many it rejected.
fn looks(ks: [&Knower; 3]) -> Option<(usize, usize)> {
    let mut total = (0, 0);
    for k in ks {
        match k {
            Knower::Adapted {
                accepted, rejected, ..
            } => {
                total.0 += accepted + rejected;
                total.1 += rejected;
            }
            _ => return None,
        }
    }
    Some(total)
}

/// The bend struck half-way through the iCub's runs.
const BEND: Change = Change::Bend {
    joint: 7,
    axis: [0.0, 1.0, 0.0],
    deg: 3.0,
};

/// The tasks on the real iCub, three ways side by side, with the forearm bent 3° half-way.
fn acting(cfg: &RealReportConfig, camera: &Camera, log: Progress) -> Result<Vec<WayRun>> {
    use crate::tasks::on_real_body::{AssemblyTrials, align_run, icub_assembly_run, reach_run};
    let body = RealBody::load(&cfg.examples.join("icub-real.toml"))?;
    let scene = crate::tasks::scene::Scene::builtin(&cfg.icub_scene)?;
    let (schema, adapter) = crate::tasks::on_real_body::learn_seen(&body, camera, 2000, 1, None)?;
    let bend_at = |at: usize| MidRun { at, change: BEND };
    let ways = vec![
        Knower::Nominal,
        Knower::Learnt(Box::new(schema.clone())),
        Knower::adapted(schema.clone(), adapter.clone())?,
    ];
    let mut out = Vec::new();
    for mut k in ways {
        let name = k.name();
        let t0 = Instant::now();
        let half = cfg.acting_reaches / 2;
        let reach = reach_run(
            &body,
            camera,
            &mut k,
            cfg.acting_reaches,
            Some(&bend_at(half)),
            31,
        )?;
        // Each task starts from what the schema knew before the run.
        let mut k2 = fresh(&k, &schema, &adapter)?;
        let aligns = align_run(
            &body,
            camera,
            &mut k2,
            cfg.acting_aligns,
            Some(&bend_at(cfg.acting_aligns / 2)),
            -60.0,
            32,
        )?;
        let mut k3 = fresh(&k, &schema, &adapter)?;
        let bend = bend_at(cfg.acting_assemblies / 2);
        let trials = AssemblyTrials {
            body: &body,
            camera,
            scene: &scene,
            trials: cfg.acting_assemblies,
            change: Some(&bend),
            seed: 33,
        };
        let assemblies = icub_assembly_run(&trials, &mut k3)?;
        log(&format!(
            "acting, {name}: {} reaches, {} alignments, {} assemblies ({:.1} s)",
            reach.len(),
            aligns.len(),
            assemblies.len(),
            t0.elapsed().as_secs_f64()
        ));
        out.push(WayRun {
            name,
            reach,
            aligns,
            assemblies,
            looks: looks([&k, &k2, &k3]),
        });
    }
    Ok(out)
}

/// The two-arm Staubli cell on real arms, three ways, an elbow encoder slipping 2° half-way.
fn pair_acting(cfg: &RealReportConfig, camera: &Camera, log: Progress) -> Result<Vec<PairWayRun>> {
    use crate::tasks::on_real_body::{
        AssemblyTrials, camera_of_pusher, learn_seen, pair_assembly_run,
    };
    let file = cfg.examples.join("staubli-tx90l-real.toml");
    let body = RealBody::load(&file)?;
    let scene = crate::tasks::scene::Scene::builtin("staubli-fuse-box")?;
    let ranges = crate::tasks::on_real_body::pair_cell_ranges()?;
    let (schema, adapter) = learn_seen(&body, camera, 2000, 1, Some(ranges.clone()))?;
    // The pusher's schema: the camera's view of it, in its own base frame.
    let pusher_camera = camera_of_pusher(camera, &scene)?;
    let (pusher_schema, pusher_adapter) =
        learn_seen(&body, &pusher_camera, 2000, 2, Some(ranges.clone()))?;
    let slip = MidRun {
        at: cfg.acting_pair_assemblies / 2,
        change: Change::Slip { joint: 2, deg: 2.0 },
    };
    let mut slipped = body.clone();
    slip.change.apply(&mut slipped)?;
    // Each arm's schema at the end against the slipped arms, in the cell's ranges.
    let end_error = |k: &Knower, cam: &Camera| -> Result<Option<f64>> {
        Ok(match k.knowledge() {
            Knowledge::Schema(s) => Some(
                crate::observe::evaluate_in(&s, &slipped, cam, 2000, 9, Some(ranges.clone()))?
                    .rmse_mm,
            ),
            _ => None,
        })
    };
    let mut out = Vec::new();
    for mut k in [
        Knower::Nominal,
        Knower::Learnt(Box::new(schema.clone())),
        Knower::adapted(schema.clone(), adapter.clone())?,
    ] {
        let name = k.name();
        let mut pusher = fresh(&k, &pusher_schema, &pusher_adapter)?;
        let trials = AssemblyTrials {
            body: &body,
            camera,
            scene: &scene,
            trials: cfg.acting_pair_assemblies,
            change: Some(&slip),
            seed: 41,
        };
        let runs = pair_assembly_run(&trials, &mut k, &mut pusher, &ranges)?;
        let end_mm = (end_error(&k, camera)?, end_error(&pusher, &pusher_camera)?);
        log(&format!(
            "acting, Staubli pair, {name}: {} trials, schemas at the end {:?} / {:?} mm",
            runs.len(),
            end_mm.0,
            end_mm.1
        ));
        out.push(PairWayRun { name, runs, end_mm });
    }
    Ok(out)
}
