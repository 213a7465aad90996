//! Pose goals at TRAC-IK's precision: full 6-D pose goals (the description's hand poses at
//! uniform in-limit postures) on the UR5, the Panda, the iiwa14 and the iCub's arm and torso,
//! reached by the body and by TRAC-IK (PyPI `pytracik`, a worker process,
//! `python/bench/tracik_pose.py`) in one run: goal by goal, alternated, both on one pinned core,
//! from the same start. Both answers are judged by the description's forward kinematics.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use nalgebra::{Isometry3, Quaternion, UnitQuaternion};

use super::Progress;
use super::pose_paths::{PathConfig, PathRow, follow_paths, lines, paths};
use crate::body::{Body, BodyBuilder, BodySpec, PoseGoal};
use crate::error::{Error, Result};
use crate::kinematics::urdf;
use crate::pmp::orientation::Orientation;

/// What the report runs.
#[derive(Debug, Clone)]
pub struct PrecisionConfig {
    /// Goals per robot.
    pub goals: usize,
    /// The goals' seed.
    pub seed: u64,
    /// The folder holding the UR5, Panda and iiwa URDF fixtures.
    pub fixtures: PathBuf,
    /// The TRAC-IK worker script; `None`: the body alone.
    pub tracik: Option<PathBuf>,
    /// The Python that runs it.
    pub python: String,
    /// The core both solvers are pinned to, one goal at a time.
    pub core: usize,
    /// Where the iCub's URDF (written from its description for TRAC-IK) goes.
    pub scratch: PathBuf,
    /// The paths followed on each robot.
    pub paths: PathConfig,
    /// Babbled samples the learnt chain schema of each robot is fitted to; 0: no learnt row.
    pub learnt_samples: usize,
    /// The noise on each babbled coordinate (mm, standard deviation).
    pub learnt_noise_mm: f64,
}

impl Default for PrecisionConfig {
    fn default() -> Self {
        PrecisionConfig {
            goals: 300,
            seed: 36,
            fixtures: "tests/fixtures/urdf".into(),
            tracik: Some("python/bench/tracik_pose.py".into()),
            python: "python3".into(),
            core: 0,
            scratch: std::env::temp_dir(),
            paths: PathConfig::default(),
            learnt_samples: 2000,
            learnt_noise_mm: 0.5,
        }
    }
}

impl PrecisionConfig {
    /// 20 goals per robot: seconds.
    pub fn quick(mut self) -> Self {
        self.goals = 20;
        self.paths.paths = 2;
        self.paths.lines = 2;
        self.learnt_samples = 500;
        self
    }
}

/// Loose: within 1 mm and 1°; tight: within 0.01 mm and 0.01°.
pub const LOOSE: (f64, f64) = (1.0, 1.0);
/// See [`LOOSE`].
pub const TIGHT: (f64, f64) = (0.01, 0.01);

/// One solver on one robot.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SolverRow {
    /// The robot and its chain.
    pub robot: String,
    /// `bodyschema` or `TRAC-IK`.
    pub solver: String,
    /// Goals tried.
    pub goals: usize,
    /// Share within [`LOOSE`] by the description's forward kinematics.
    pub loose: f64,
    /// Share within [`TIGHT`].
    pub tight: f64,
    /// Per-goal time on the pinned core (µs): median, mean.
    pub median_us: f64,
    /// See `median_us`.
    pub mean_us: f64,
    /// Answers with a joint outside its limits (counted as failures).
    pub out_of_limits: usize,
    /// All goals in one batch on every core, wall time per goal (µs); the body only.
    pub batch_us: Option<f64>,
    /// Share reached within the pose tolerance in the body's own model; a learnt body only.
    pub in_model: Option<f64>,
}

/// The report's results.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PrecisionResult {
    /// Two rows per robot (the body's, then TRAC-IK's), or one without TRAC-IK.
    pub rows: Vec<SolverRow>,
    /// Per robot, the largest distance (mm) and angle (deg) between TRAC-IK's model and the
    /// description at the goals' postures: whether both solve for one robot.
    pub model_gap: Vec<(String, f64, f64)>,
    /// The cores the batches ran on.
    pub threads: usize,
    /// The paths' settings.
    pub path_config: PathConfig,
    /// Per robot, the body's paths and TRAC-IK's.
    pub paths: Vec<PathRow>,
    /// Per robot, the body's straight lines and TRAC-IK's.
    pub lines: Vec<PathRow>,
    /// Per robot, the body with a chain schema learnt from babbling, on the same goals, one at
    /// a time on the pinned core.
    pub learnt: Vec<SolverRow>,
    /// The learnt schemas' babbled samples and their noise (mm).
    pub learnt_from: (usize, f64),
}

/// One robot of the report: its label, the exact body for pose goals, and its URDF for TRAC-IK
/// (file, base link, tip link).
struct Case {
    label: String,
    body: Body,
    urdf: (PathBuf, String, String),
    spec: BodySpec,
}

fn cases(cfg: &PrecisionConfig) -> Result<Vec<Case>> {
    let mut out = Vec::new();
    for (file, base, tip, label) in [
        ("ur5.urdf", "base_link", "tool0", "UR5 (6 DoF)"),
        ("panda.urdf", "panda_link0", "panda_link8", "Panda (7 DoF)"),
        (
            "iiwa14.urdf",
            "iiwa_link_0",
            "iiwa_link_ee",
            "iiwa14 (7 DoF)",
        ),
    ] {
        let path = cfg.fixtures.join(file);
        let b = Body::urdf(&path, base, tip);
        let spec = b.spec().clone();
        let body = b.exact().pose_goals(super::pose::LEVER_M).build()?;
        out.push(Case {
            label: label.into(),
            body,
            urdf: (path, base.into(), tip.into()),
            spec,
        });
    }
    let b = Body::builtin("icub").chain("right_arm_torso");
    let spec = b.spec().clone();
    let icub = b.exact().pose_goals(super::pose::LEVER_M).build()?;
    let path = cfg.scratch.join("bodyschema-icub.urdf");
    crate::io::write_atomic(&path, urdf::to_urdf(icub.chain().model()).as_bytes())?;
    out.push(Case {
        label: "iCub arm + torso (10 DoF)".into(),
        body: icub,
        urdf: (path, "root".into(), "r_palm".into()),
        spec,
    });
    Ok(out)
}

/// The TRAC-IK worker process.
pub struct TracIk {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    line: String,
}

impl TracIk {
    fn start(
        cfg: &PrecisionConfig,
        script: &Path,
        urdf: &(PathBuf, String, String),
    ) -> Result<TracIk> {
        let mut child = Command::new(&cfg.python)
            .arg(script)
            .args(["--urdf", &urdf.0.to_string_lossy()])
            .args(["--base", &urdf.1, "--tip", &urdf.2])
            .args(["--core", &cfg.core.to_string()])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .map_err(|e| {
                Error::Invalid(format!(
                    "TRAC-IK worker ({} {}): {e}",
                    cfg.python,
                    script.display()
                ))
            })?;
        let stdin = child.stdin.take().expect("piped");
        let stdout = BufReader::new(child.stdout.take().expect("piped"));
        let mut w = TracIk {
            child,
            stdin,
            stdout,
            line: String::new(),
        };
        let ready = w.read()?;
        if !ready.starts_with("ready") {
            return Err(Error::Invalid(format!(
                "TRAC-IK worker: '{ready}' (is pytracik installed? pip install pytracik)"
            )));
        }
        Ok(w)
    }

    fn read(&mut self) -> Result<String> {
        self.line.clear();
        self.stdout
            .read_line(&mut self.line)
            .map_err(|e| Error::Invalid(format!("TRAC-IK worker: {e}")))?;
        if self.line.is_empty() {
            return Err(Error::Invalid(
                "TRAC-IK worker ended (is pytracik installed? pip install pytracik)".into(),
            ));
        }
        Ok(self.line.trim().to_string())
    }

    fn ask(&mut self, request: &str) -> Result<Vec<f64>> {
        writeln!(self.stdin, "{request}")
            .and_then(|_| self.stdin.flush())
            .map_err(|e| Error::Invalid(format!("TRAC-IK worker: {e}")))?;
        let a = self.read()?;
        let mut w = a.split_whitespace();
        let head = w.next().unwrap_or("");
        let nums: Vec<f64> = w.filter_map(|v| v.parse().ok()).collect();
        match head {
            "ok" => Ok(nums),
            "fail" => Ok(nums.into_iter().take(1).collect()),
            _ if request.starts_with("fk") => Ok(a
                .split_whitespace()
                .filter_map(|v| v.parse().ok())
                .collect()),
            _ => Err(Error::Invalid(format!("TRAC-IK worker: '{a}'"))),
        }
    }

    /// TRAC-IK's answer to `goal` from `seed`: the time of its call (µs), and the posture if it
    /// found one.
    pub(super) fn ik(&mut self, goal: &PoseGoal, seed: &[f64]) -> Result<(f64, Option<Vec<f64>>)> {
        let Orientation::Full(q) = goal.orientation else {
            return Err(Error::Invalid("TRAC-IK takes full poses".into()));
        };
        let p = goal.position_m;
        let mut req = format!(
            "ik {} {} {} {} {} {} {}",
            p[0], p[1], p[2], q.w, q.i, q.j, q.k
        );
        for v in seed {
            req += &format!(" {v}");
        }
        let a = self.ask(&req)?;
        Ok((a[0], (a.len() > 1).then(|| a[1..].to_vec())))
    }

    /// TRAC-IK's own model's tip pose at `q`.
    fn fk(&mut self, q: &[f64]) -> Result<Isometry3<f64>> {
        let mut req = "fk".to_string();
        for v in q {
            req += &format!(" {v}");
        }
        let a = self.ask(&req)?;
        if a.len() != 7 {
            return Err(Error::Invalid(format!("TRAC-IK worker's fk: {a:?}")));
        }
        let r = UnitQuaternion::from_quaternion(Quaternion::new(a[3], a[4], a[5], a[6]));
        Ok(Isometry3::from_parts(
            nalgebra::Translation3::new(a[0], a[1], a[2]),
            r,
        ))
    }
}

impl Drop for TracIk {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The description's hand pose at `q`.
pub(super) fn hand(body: &Body, q: &[f64]) -> Result<Isometry3<f64>> {
    let chain = body.chain();
    let mut ws = chain.workspace();
    let mut poses = vec![Isometry3::identity(); chain.n_points()];
    chain.poses(&mut ws, q, &mut poses)?;
    Ok(poses[0])
}

/// The distance (mm) and angle (deg) between two poses; the angle from the relative
/// quaternion's sine and cosine, exact to rounding near 0.
fn gap(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = (a.translation.vector - b.translation.vector).norm() * 1e3;
    let r = a.rotation.inverse() * b.rotation;
    let angle = 2.0 * r.imag().norm().atan2(r.scalar().abs());
    (d, angle.to_degrees())
}

/// How far past a limit an answer may be and still count as within it (rad): pytracik holds
/// the limits in single precision (2π as 6.2831854820251465).
const LIMIT_SLACK: f64 = 1e-6;

/// A posture's errors from `goal` (mm, deg) by the description, `None` outside the limits.
pub(super) fn judge(body: &Body, goal: &PoseGoal, q: &[f64]) -> Result<Option<(f64, f64)>> {
    let outside =
        body.limits().iter().zip(q).any(|((lo, hi), v)| {
            !(v.is_finite() && *v >= lo - LIMIT_SLACK && *v <= hi + LIMIT_SLACK)
        });
    if outside || q.len() != body.dof() {
        return Ok(None);
    }
    let Orientation::Full(r) = goal.orientation else {
        return Err(Error::Invalid("full poses only".into()));
    };
    let want = Isometry3::from_parts(
        nalgebra::Translation3::from(nalgebra::Vector3::from(goal.position_m)),
        r,
    );
    Ok(Some(gap(&want, &hand(body, q)?)))
}

/// Rows of (error or out of limits, µs) as a [`SolverRow`].
fn row(
    robot: &str,
    solver: &str,
    results: &[(Option<(f64, f64)>, f64)],
    batch_us: Option<f64>,
) -> SolverRow {
    let n = results.len().max(1) as f64;
    let within = |(mm, deg): (f64, f64)| {
        results
            .iter()
            .filter(|(e, _)| e.is_some_and(|(a, b)| a <= mm && b <= deg))
            .count() as f64
            / n
    };
    let mut us: Vec<f64> = results.iter().map(|(_, t)| *t).collect();
    us.sort_by(f64::total_cmp);
    SolverRow {
        robot: robot.into(),
        solver: solver.into(),
        goals: results.len(),
        loose: within(LOOSE),
        tight: within(TIGHT),
        median_us: us.get(us.len() / 2).copied().unwrap_or(f64::NAN),
        mean_us: us.iter().sum::<f64>() / n,
        out_of_limits: results.iter().filter(|(e, _)| e.is_none()).count(),
        batch_us,
        in_model: None,
    }
}

/// Pins the calling thread to `core`.
fn pin(core: usize) {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; the call reads it and changes only the
    // calling thread's affinity.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(core, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

/// Runs the report: for each robot, the goals one at a time, the body then TRAC-IK, both on the
/// pinned core; then the body's batch on every core.
pub fn pose_precision(cfg: &PrecisionConfig, log: Progress) -> Result<PrecisionResult> {
    let core = cfg.core;
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .start_handler(move |_| pin(core))
        .build()
        .map_err(|e| Error::Invalid(format!("a one-thread pool: {e}")))?;
    let mut rows = Vec::new();
    let mut model_gap = Vec::new();
    let (mut path_rows, mut line_rows, mut learnt_rows) = (Vec::new(), Vec::new(), Vec::new());
    for case in cases(cfg)? {
        let body = &case.body;
        let goals = super::pose::goals(body, cfg.goals, cfg.seed, false)?;
        let mut tracik = cfg
            .tracik
            .as_ref()
            .map(|s| TracIk::start(cfg, s, &case.urdf))
            .transpose()?;
        let (mut mine, mut theirs) = (Vec::new(), Vec::new());
        let mut worst_gap: (f64, f64) = (0.0, 0.0);
        let postures = body.twin().truth.random_postures(cfg.goals, cfg.seed);
        for (g, q0) in goals.iter().zip(&postures) {
            let r = one
                .install(|| body.reach_pose(std::slice::from_ref(g)))?
                .pop()
                .expect("one goal, one reach");
            mine.push((judge(body, g, &r.reach.q)?, r.time_s * 1e6));
            if let Some(t) = tracik.as_mut() {
                let (us, q) = t.ik(g, body.start())?;
                let e = match q {
                    Some(q) => judge(body, g, &q)?,
                    None => Some((f64::INFINITY, f64::INFINITY)),
                };
                theirs.push((e, us));
                // Both models at the goal's own posture.
                let (d, a) = gap(&hand(body, q0)?, &t.fk(q0)?);
                worst_gap = (worst_gap.0.max(d), worst_gap.1.max(a));
            }
        }
        let t = std::time::Instant::now();
        body.reach_pose(&goals)?;
        let batch_us = t.elapsed().as_secs_f64() * 1e6 / goals.len().max(1) as f64;
        rows.push(row(&case.label, "bodyschema", &mine, Some(batch_us)));
        if tracik.is_some() {
            rows.push(row(&case.label, "TRAC-IK", &theirs, None));
            model_gap.push((case.label.clone(), worst_gap.0, worst_gap.1));
        }
        let cases = paths(body, &cfg.paths)?;
        let label = (case.label.as_str(), "bodyschema");
        path_rows.extend(follow_paths(label, body, &cases, &one, tracik.as_mut())?);
        let straight = lines(body, &cfg.paths)?;
        line_rows.extend(follow_paths(label, body, &straight, &one, tracik.as_mut())?);
        if cfg.learnt_samples > 0 {
            let learnt = learnt_body(&case, cfg)?;
            let mut times = Vec::with_capacity(goals.len());
            let mut in_model = 0;
            for g in &goals {
                let r = one
                    .install(|| learnt.reach_pose(std::slice::from_ref(g)))?
                    .pop()
                    .expect("one goal, one reach");
                in_model += usize::from(r.reach.reached());
                times.push((judge(body, g, &r.reach.q)?, r.time_s * 1e6));
            }
            let mut learnt_row = row(&case.label, "bodyschema, learnt chain", &times, None);
            learnt_row.in_model = Some(in_model as f64 / goals.len().max(1) as f64);
            learnt_rows.push(learnt_row);
        }
        if body.dof() > 6 {
            // A redundant arm held toward the middle of its ranges within its null space.
            let mid: Vec<f64> = body.limits().iter().map(|(a, b)| 0.5 * (a + b)).collect();
            let mut held = BodyBuilder::of_spec(case.spec.clone())
                .exact()
                .pose_goals(super::pose::LEVER_M)
                .build()?;
            held.set_pose_rest(Some(&mid))?;
            let label = (case.label.as_str(), "bodyschema, rest posture");
            path_rows.extend(follow_paths(label, &held, &cases, &one, None)?);
        }
        let last: Vec<String> = rows
            .iter()
            .rev()
            .take(2)
            .map(|r| {
                format!(
                    "{} {:.1} / {:.1} % in {:.0} µs",
                    r.solver,
                    100.0 * r.loose,
                    100.0 * r.tight,
                    r.median_us
                )
            })
            .collect();
        log(&format!("{}: {}", case.label, last.join("; ")));
    }
    Ok(PrecisionResult {
        rows,
        model_gap,
        threads: rayon::current_num_threads(),
        path_config: cfg.paths,
        paths: path_rows,
        lines: line_rows,
        learnt: learnt_rows,
        learnt_from: (cfg.learnt_samples, cfg.learnt_noise_mm),
    })
}

/// The case's robot with a chain schema fitted to `cfg.learnt_samples` babbled samples of its
/// description (its hand's markers among the points), for pose goals.
fn learnt_body(case: &Case, cfg: &PrecisionConfig) -> Result<Body> {
    use crate::babble::{BabbleParams, babble};
    use crate::schema::chain_fit::ChainFitParams;
    use crate::schema::fit::fit_chain_schema;
    let chain = case.body.chain();
    let data = babble(
        chain,
        &BabbleParams {
            samples: cfg.learnt_samples,
            seed: cfg.seed,
            noise_mm: cfg.learnt_noise_mm,
            ..BabbleParams::default()
        },
    )?;
    let (schema, _) = fit_chain_schema(
        &data,
        Some(chain),
        false,
        &ChainFitParams::default(),
        &mut |_, _| true,
    )?;
    BodyBuilder::of_spec(case.spec.clone())
        .schema(schema)
        .pose_goals(super::pose::LEVER_M)
        .build()
}
