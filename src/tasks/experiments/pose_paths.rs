//! Pose paths beside TRAC-IK: Cartesian trajectories of full-pose goals a few millimetres apart,
//! followed by the body on one branch (`Body::reach_pose_path`) and by TRAC-IK seeded with its
//! previous answer, as its users follow a path. Each path is the description's hand poses along
//! a straight joint-space segment, so a continuous solution exists. Both solvers' steps are
//! judged alike: by the description's forward kinematics, and against the least joint motion
//! the step requires (`body::on_branch`).

use rand::{RngExt, SeedableRng};

use super::pose_precision::{LOOSE, TIGHT, TracIk, hand, judge};
use crate::body::{Body, PoseGoal, on_branch};
use crate::error::Result;
use crate::pmp::orientation::Orientation;

/// The paths of a run.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct PathConfig {
    /// Paths per robot.
    pub paths: usize,
    /// How far the generating joint segment moves (rad, Euclidean over the joints).
    pub span_rad: f64,
    /// The hand moves at most this between goals (mm).
    pub step_mm: f64,
    /// The paths' seed.
    pub seed: u64,
    /// Straight lines per robot: the hand's pose at a seeded posture carried along a seeded
    /// direction, its orientation held; they may leave the reachable set or meet a singular
    /// posture, where a continuous solution ends.
    pub lines: usize,
    /// Each line's length (mm).
    pub line_mm: f64,
}

impl Default for PathConfig {
    fn default() -> Self {
        PathConfig {
            paths: 10,
            span_rad: 0.8,
            step_mm: 4.0,
            seed: 360,
            lines: 10,
            line_mm: 200.0,
        }
    }
}

/// One solver's paths on one robot.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PathRow {
    /// The robot and its chain.
    pub robot: String,
    /// `bodyschema` or `TRAC-IK`.
    pub solver: String,
    /// Paths tried.
    pub paths: usize,
    /// Goals over all paths.
    pub goals: usize,
    /// Share of the goals reached within [`TIGHT`] on the branch (by the rule of
    /// [`on_branch`] from the previous answer).
    pub followed: f64,
    /// The same within [`LOOSE`].
    pub followed_loose: f64,
    /// Paths whose every goal was followed.
    pub complete: usize,
    /// Steps that changed branch.
    pub branch_changes: usize,
    /// Goals with no answer within the limits (TRAC-IK: none found, or one outside them; the
    /// body: the goals past a break).
    pub no_answer: usize,
    /// Paths the solver itself said break (the body's [`crate::body::PathBreak`]; TRAC-IK says
    /// nothing of it).
    pub said_broken: usize,
    /// The largest joint motion of a step per mm the hand moves (deg/mm).
    pub max_deg_per_mm: f64,
    /// Per-step time on the pinned core, median (µs).
    pub median_us: f64,
}

/// A path's start posture and its goals.
pub struct PosePathCase {
    start: Vec<f64>,
    goals: Vec<PoseGoal>,
}

impl PosePathCase {
    /// The posture the path starts from.
    pub fn start(&self) -> &[f64] {
        &self.start
    }
    /// The path's goals, in order.
    pub fn goals(&self) -> &[PoseGoal] {
        &self.goals
    }
}

/// `cfg.paths` paths on `body`: from a seeded posture within the limits (1 % of each range in
/// from them), `span_rad` along a seeded direction (clamped to that band), sampled so the hand
/// moves at most `step_mm` between goals.
pub fn paths(body: &Body, cfg: &PathConfig) -> Result<Vec<PosePathCase>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed);
    let lims = body.limits();
    let inner = |l: &(f64, f64), u: f64| l.0 + (l.1 - l.0) * (0.01 + 0.98 * u);
    let mut out = Vec::with_capacity(cfg.paths);
    for _ in 0..cfg.paths {
        let a: Vec<f64> = lims.iter().map(|l| inner(l, rng.random())).collect();
        let d: Vec<f64> = lims.iter().map(|_| rng.random::<f64>() - 0.5).collect();
        let norm = d.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
        let b: Vec<f64> = a
            .iter()
            .zip(&d)
            .zip(&lims)
            .map(|((a, d), l)| (a + cfg.span_rad * d / norm).clamp(inner(l, 0.0), inner(l, 1.0)))
            .collect();
        let at = |s: f64| -> Vec<f64> { a.iter().zip(&b).map(|(x, y)| x + s * (y - x)).collect() };
        let fine = 400;
        let mut longest: f64 = 0.0;
        let mut last = hand(body, &at(0.0))?.translation.vector;
        for i in 1..=fine {
            let p = hand(body, &at(i as f64 / fine as f64))?.translation.vector;
            longest = longest.max((p - last).norm() * 1e3);
            last = p;
        }
        let n = ((longest * fine as f64 / cfg.step_mm).ceil() as usize).max(2);
        let goals = (0..=n)
            .map(|i| {
                let p = hand(body, &at(i as f64 / n as f64))?;
                Ok(PoseGoal {
                    position_m: p.translation.vector.into(),
                    orientation: Orientation::Full(p.rotation),
                })
            })
            .collect::<Result<_>>()?;
        out.push(PosePathCase { start: a, goals });
    }
    Ok(out)
}

/// `cfg.lines` straight lines on `body`: from the hand's pose at a seeded posture within the
/// limits (1 % of each range in from them), `line_mm` along a seeded direction in `step_mm`
/// steps, the orientation held.
pub fn lines(body: &Body, cfg: &PathConfig) -> Result<Vec<PosePathCase>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x6c69_6e65);
    let lims = body.limits();
    let mut out = Vec::with_capacity(cfg.lines);
    for _ in 0..cfg.lines {
        let a: Vec<f64> = lims
            .iter()
            .map(|l| l.0 + (l.1 - l.0) * (0.01 + 0.98 * rng.random::<f64>()))
            .collect();
        let p = hand(body, &a)?;
        let d = loop {
            let v = nalgebra::Vector3::new(
                rng.random::<f64>() - 0.5,
                rng.random::<f64>() - 0.5,
                rng.random::<f64>() - 0.5,
            );
            if let Some(u) = v.try_normalize(1e-3) {
                break u;
            }
        };
        let n = (cfg.line_mm / cfg.step_mm).ceil().max(1.0) as usize;
        let goals = (0..=n)
            .map(|i| PoseGoal {
                position_m: (p.translation.vector + d * (cfg.line_mm * 1e-3 * i as f64 / n as f64))
                    .into(),
                orientation: Orientation::Full(p.rotation),
            })
            .collect();
        out.push(PosePathCase { start: a, goals });
    }
    Ok(out)
}

/// One solver's answers along one path: per goal, the posture (if any) and the time (µs).
type Answers = Vec<(Option<Vec<f64>>, f64)>;

/// Tallies one solver's answers on a robot's paths into a row.
struct Tally {
    goals: usize,
    followed: usize,
    followed_loose: usize,
    complete: usize,
    branch_changes: usize,
    no_answer: usize,
    said_broken: usize,
    max_deg_per_mm: f64,
    us: Vec<f64>,
}

impl Tally {
    fn new() -> Tally {
        Tally {
            goals: 0,
            followed: 0,
            followed_loose: 0,
            complete: 0,
            branch_changes: 0,
            no_answer: 0,
            said_broken: 0,
            max_deg_per_mm: 0.0,
            us: Vec::new(),
        }
    }

    /// Judges one path's answers: each within [`TIGHT`] by the description, and each step from
    /// the previous answer on the branch.
    fn path(&mut self, body: &Body, case: &PosePathCase, answers: &Answers) -> Result<()> {
        let mut all = true;
        let mut prev: Option<&Vec<f64>> = None;
        for (k, (g, (q, us))) in case.goals.iter().zip(answers).enumerate() {
            self.goals += 1;
            if us.is_finite() {
                self.us.push(*us);
            }
            let Some(q) = q else {
                self.no_answer += 1;
                all = false;
                prev = None;
                continue;
            };
            let Some((mm, deg)) = judge(body, g, q)? else {
                // Outside the limits: a failure, and no posture to step from.
                self.no_answer += 1;
                all = false;
                prev = None;
                continue;
            };
            let loose = mm <= LOOSE.0 && deg <= LOOSE.1;
            let mut ok = mm <= TIGHT.0 && deg <= TIGHT.1;
            let mut on = true;
            if let Some(p) = prev {
                let jump = p
                    .iter()
                    .zip(q)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                // Within the limits up to pytracik's single-precision slack: held to them.
                let held: Vec<f64> = p
                    .iter()
                    .zip(body.limits())
                    .map(|(v, (lo, hi))| v.clamp(lo, hi))
                    .collect();
                let required = body.pose_least_motion_rad(g, &held)?;
                if !on_branch(jump, required) {
                    self.branch_changes += 1;
                    ok = false;
                    on = false;
                }
                let moved = (nalgebra::Vector3::from(g.position_m)
                    - nalgebra::Vector3::from(case.goals[k - 1].position_m))
                .norm()
                    * 1e3;
                if moved > 1e-3 {
                    self.max_deg_per_mm = self.max_deg_per_mm.max(jump.to_degrees() / moved);
                }
            }
            self.followed += usize::from(ok);
            self.followed_loose += usize::from(loose && on);
            all &= ok;
            prev = Some(q);
        }
        self.complete += usize::from(all && answers.len() == case.goals.len());
        Ok(())
    }

    fn row(mut self, robot: &str, solver: &str, paths: usize) -> PathRow {
        self.us.sort_by(f64::total_cmp);
        PathRow {
            robot: robot.into(),
            solver: solver.into(),
            paths,
            goals: self.goals,
            followed: self.followed as f64 / self.goals.max(1) as f64,
            followed_loose: self.followed_loose as f64 / self.goals.max(1) as f64,
            complete: self.complete,
            branch_changes: self.branch_changes,
            no_answer: self.no_answer,
            said_broken: self.said_broken,
            max_deg_per_mm: self.max_deg_per_mm,
            median_us: self.us.get(self.us.len() / 2).copied().unwrap_or(f64::NAN),
        }
    }
}

/// Follows every path with the body (on `pool`, one pinned thread) and, path by path in turn,
/// with TRAC-IK seeded by its previous answer; one row per solver.
pub fn follow_paths(
    (label, solver): (&str, &str),
    body: &Body,
    cases: &[PosePathCase],
    pool: &rayon::ThreadPool,
    mut tracik: Option<&mut TracIk>,
) -> Result<Vec<PathRow>> {
    let (mut mine, mut theirs) = (Tally::new(), Tally::new());
    for case in cases {
        let out = pool.install(|| body.reach_pose_path(&case.goals, &case.start))?;
        let mut answers: Answers = out
            .steps
            .iter()
            .map(|s| (Some(s.reach.reach.q.clone()), s.reach.time_s * 1e6))
            .collect();
        // The goals past a break are not tried: no time.
        answers.resize(case.goals.len(), (None, f64::NAN));
        mine.said_broken += usize::from(!out.complete());
        mine.path(body, case, &answers)?;
        if let Some(t) = tracik.as_deref_mut() {
            let mut seed = case.start.clone();
            let mut answers: Answers = Vec::with_capacity(case.goals.len());
            for g in &case.goals {
                let (us, q) = t.ik(g, &seed)?;
                if let Some(q) = &q {
                    seed.clone_from(q);
                }
                answers.push((q, us));
            }
            theirs.path(body, case, &answers)?;
        }
    }
    let mut rows = vec![mine.row(label, solver, cases.len())];
    if tracik.is_some() {
        rows.push(theirs.row(label, "TRAC-IK", cases.len()));
    }
    Ok(rows)
}
