//! What the robot sees of itself (SPEC §10): a real body that is not its description
//! ([`real_body`]), a camera that errs ([`camera`]), and babbling through them: joint readings in,
//! seen positions out, with the truth kept apart for scoring only.

pub mod active;
pub mod camera;
pub mod feasible;
pub mod looking;
pub mod real_body;

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::babble::{BabbleParams, Dataset, babble};
use crate::error::{Error, Result};
use camera::{Camera, Sighting};
use real_body::RealBody;

/// Observations of a real body: the data a schema learns from (joint readings, seen positions)
/// and, for scoring only, where a perfect camera would have seen the points.
#[derive(Debug, Clone)]
pub struct Observed {
    /// What the schema learns from: the joint readings (rad) and the seen positions (m, camera
    /// frame) of every kept frame.
    pub data: Dataset,
    /// Per kept sample, `3·points` noiseless camera-frame positions (m).
    pub truth: Vec<f64>,
    /// Per kept sample: was it a wrong detection?
    pub outlier: Vec<bool>,
    /// Frames the camera dropped.
    pub dropped: usize,
}

/// Babble the real body `frames` times (readings uniform in the description's limits, or in
/// `ranges`) and record what the camera sees; dropped frames are left out.
pub fn babble_seen(
    body: &RealBody,
    camera: &Camera,
    frames: usize,
    seed: u64,
    ranges: Option<Vec<crate::kinematics::Limits>>,
) -> Result<Observed> {
    // The readings are the description's babbling; only what is seen differs.
    let mut data = babble(
        &body.nominal,
        &BabbleParams {
            samples: frames,
            seed,
            ranges,
            ..BabbleParams::default()
        },
    )?;
    let n = data.n_joints();
    let m = data.n_outputs();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ camera.seed.rotate_left(17) ^ 0x0b5e);
    let mut ws = body.workspace();
    let mut x = vec![0.0; m];
    let (mut q, mut seen, mut truth, mut outlier) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut dropped = 0;
    for i in 0..data.len() {
        let qi = &data.q[i * n..(i + 1) * n];
        let Some(l) = look(body, camera, &mut rng, &mut ws, qi, &mut x)? else {
            dropped += 1;
            continue;
        };
        q.extend_from_slice(qi);
        seen.extend_from_slice(&l.seen);
        truth.extend_from_slice(&l.truth);
        outlier.push(l.outlier);
    }
    data.q = q;
    data.x = seen;
    data.meta.samples = outlier.len();
    data.meta.noise_mm = camera.noise.iter().fold(0.0, |a: f64, b| a.max(*b)) * 1e3;
    Ok(Observed {
        data,
        truth,
        outlier,
        dropped,
    })
}

/// One look at the real body: what the camera saw of its points and, for scoring only, where a
/// perfect camera at its pose would have seen them.
#[derive(Debug, Clone, PartialEq)]
pub struct Look {
    /// The seen positions (m, camera frame), three per point.
    pub seen: Vec<f64>,
    /// The noiseless camera-frame positions (m), three per point.
    pub truth: Vec<f64>,
    /// Whether a point's sighting was a wrong detection.
    pub outlier: bool,
}

/// Look at the real body with its encoders reading `q`: `None` when the camera dropped the frame.
/// `x` is scratch of `3·points` values.
pub fn look(
    body: &RealBody,
    camera: &Camera,
    rng: &mut ChaCha8Rng,
    ws: &mut real_body::RealWorkspace,
    q: &[f64],
    x: &mut [f64],
) -> Result<Option<Look>> {
    body.positions(ws, q, x)?;
    let mut seen = Vec::with_capacity(x.len());
    let (mut outlier, mut lost) = (false, false);
    // Every point is sighted even after one is lost, so the noise stream does not depend on it.
    for p in x.chunks_exact(3) {
        match camera.sight(rng, p) {
            Sighting::Seen(s) => seen.extend_from_slice(&s),
            Sighting::Outlier(s) => {
                outlier = true;
                seen.extend_from_slice(&s)
            }
            Sighting::Dropped => lost = true,
        }
    }
    if lost {
        return Ok(None);
    }
    let truth = x.chunks_exact(3).flat_map(|p| camera.ideal(p)).collect();
    Ok(Some(Look {
        seen,
        truth,
        outlier,
    }))
}

/// The truth sidecar of an observation file: `<file>.truth.csv`.
pub fn truth_sidecar(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".truth.csv");
    PathBuf::from(s)
}

impl Observed {
    /// Write the observations (CSV + JSON sidecar, which the trainer reads) and the truth
    /// (`<file>.truth.csv`: noiseless camera-frame positions and an outlier flag per row, which
    /// the trainer never reads).
    pub fn write(&self, path: &Path) -> Result<()> {
        self.data.write(path)?;
        if crate::io::is_stream(path) {
            return Ok(());
        }
        let mut header: Vec<String> = self
            .data
            .meta
            .points
            .iter()
            .flat_map(|p| ["x", "y", "z"].map(|c| format!("{p}_{c}_true")))
            .collect();
        header.push("outlier".into());
        let m = self.data.n_outputs();
        let mut text = header.join(",") + "\n";
        for (row, o) in self.truth.chunks_exact(m).zip(&self.outlier) {
            for v in row {
                text.push_str(&format!("{v:.9},"));
            }
            text.push_str(if *o { "1\n" } else { "0\n" });
        }
        crate::io::write_atomic(&truth_sidecar(path), text.as_bytes())
    }

    /// Read the truth sidecar of an observation file (`points` per row).
    pub fn read_truth(path: &Path, points: usize) -> Result<(Vec<f64>, Vec<bool>)> {
        let side = truth_sidecar(path);
        let text = crate::io::read_text(&side, crate::io::DATA_LIMIT, "truth sidecar")?;
        let (mut truth, mut outlier) = (Vec::new(), Vec::new());
        for (k, line) in text.lines().enumerate().skip(1) {
            let cells: Vec<&str> = line.split(',').collect();
            if cells.len() != 3 * points + 1 {
                return Err(Error::Invalid(format!(
                    "{} line {}: {} values, expected {}",
                    side.display(),
                    k + 1,
                    cells.len(),
                    3 * points + 1
                )));
            }
            for c in &cells[..3 * points] {
                truth.push(
                    c.trim()
                        .parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| {
                            Error::Invalid(format!(
                                "{} line {}: '{c}' is not a finite number",
                                side.display(),
                                k + 1
                            ))
                        })?,
                );
            }
            outlier.push(match cells[3 * points].trim() {
                "1" => true,
                "0" => false,
                other => {
                    return Err(Error::Invalid(format!(
                        "{} line {}: outlier '{other}' is not 0 or 1",
                        side.display(),
                        k + 1
                    )));
                }
            });
        }
        Ok((truth, outlier))
    }
}

/// How well a schema predicts what a perfect camera at the real camera's pose sees of the real
/// body, on `samples` fresh readings uniform over the whole joint range (seeded).
pub fn evaluate(
    schema: &crate::schema::Schema,
    body: &RealBody,
    camera: &Camera,
    samples: usize,
    seed: u64,
) -> Result<crate::schema::eval::ErrorStats> {
    evaluate_in(schema, body, camera, samples, seed, None)
}

/// [`evaluate`] on readings drawn in `ranges` (the body's limits when `None`).
pub fn evaluate_in(
    schema: &crate::schema::Schema,
    body: &RealBody,
    camera: &Camera,
    samples: usize,
    seed: u64,
    ranges: Option<Vec<crate::kinematics::Limits>>,
) -> Result<crate::schema::eval::ErrorStats> {
    let seen = babble_seen(body, &camera.clean(), samples, seed, ranges)?;
    let pred = crate::schema::eval::predict(schema, &seen.data.q);
    Ok(crate::schema::eval::ErrorStats::from_positions(
        &pred,
        &seen.truth,
    ))
}

/// How a posterior's 95 % band does on readings `q` whose noiseless sightings are `truth`
/// (row-major, m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    /// The share of points whose true error lies within the predicted 95 % radius.
    pub coverage: f64,
    /// The mean predicted 1σ over the points (mm).
    pub mean_sigma_mm: f64,
}

/// [`Band`] of `posterior` on readings `q` and their truth.
pub fn band_on(
    posterior: &crate::schema::uncertainty::Posterior,
    q: &[f64],
    truth: &[f64],
) -> Result<Band> {
    let s = posterior.schema();
    let (n, m) = (s.dof(), s.n_outputs());
    let mut ws = s.workspace();
    let mut x = vec![0.0; m];
    let (mut inside, mut total, mut sigma) = (0usize, 0usize, 0.0);
    for (q, t) in q.chunks_exact(n).zip(truth.chunks_exact(m)) {
        s.forward(&mut ws, q, &mut x);
        for (k, e) in posterior.predicted_error(q)?.iter().enumerate() {
            let d: f64 = (0..3).map(|a| (x[3 * k + a] - t[3 * k + a]).powi(2)).sum();
            inside += usize::from(d.sqrt() * 1e3 <= e.p95_mm);
            total += 1;
            sigma += e.sigma_mm;
        }
    }
    Ok(Band {
        coverage: inside as f64 / total.max(1) as f64,
        mean_sigma_mm: sigma / total.max(1) as f64,
    })
}

/// How often the true error of a schema's points lies within its own predicted 95 % radius, on
/// `samples` fresh readings over the whole range (seeded), as a perfect camera at the camera's
/// pose sees the real body.
pub fn band_coverage(
    posterior: &crate::schema::uncertainty::Posterior,
    body: &RealBody,
    camera: &Camera,
    samples: usize,
    seed: u64,
) -> Result<f64> {
    let seen = babble_seen(body, &camera.clean(), samples, seed, None)?;
    Ok(band_on(posterior, &seen.data.q, &seen.truth)?.coverage)
}

/// The same for the robot's description taken as its body (what it believes without learning).
pub fn evaluate_nominal(
    body: &RealBody,
    camera: &Camera,
    samples: usize,
    seed: u64,
) -> Result<crate::schema::eval::ErrorStats> {
    let clean = camera.clean();
    let seen = babble_seen(body, &clean, samples, seed, None)?;
    let believed = babble_seen(
        &RealBody::nominal(&body.nominal),
        &Camera::perfect(),
        samples,
        seed,
        None,
    )?;
    Ok(crate::schema::eval::ErrorStats::from_positions(
        &believed.data.x,
        &seen.truth,
    ))
}

/// The error over time of a schema followed online: at each observation, the RMSE (mm) of the
/// adapter's schema against what a perfect camera sees of the real body on a fixed set of
/// fresh readings `check_q`, and what the observation did.
pub struct Tracked {
    /// Per observation, the RMSE (mm) of the followed schema against the truth on `check_q`, after
    /// its update.
    pub error_mm: Vec<f64>,
    /// Per observation, what the adapter did with it.
    pub steps: Vec<crate::schema::adapt::AdaptStep>,
    /// Mean wall time of one update (µs).
    pub update_us: f64,
}

/// Feed `frames` observations of `body` through `camera` to `adapter` (seeded), scoring after
/// each against the noiseless truth on `check_q` (readings, row-major).
pub fn track(
    adapter: &mut crate::schema::adapt::ChainAdapter,
    body: &RealBody,
    camera: &Camera,
    frames: usize,
    seed: u64,
    check_q: &[f64],
) -> Result<Tracked> {
    let seen = babble_seen(body, camera, frames, seed, None)?;
    let clean = camera.clean();
    let n = seen.data.n_joints();
    let m = seen.data.n_outputs();
    let mut truth = Vec::with_capacity(check_q.len() / n * m);
    let mut ws = body.workspace();
    let mut x = vec![0.0; m];
    for q in check_q.chunks_exact(n) {
        body.positions(&mut ws, q, &mut x)?;
        for p in x.chunks_exact(3) {
            truth.extend_from_slice(&clean.ideal(p));
        }
    }
    let mut error_mm = Vec::new();
    let mut steps = Vec::new();
    let mut spent = 0.0;
    let mut sws = adapter.schema().workspace();
    let mut pred = vec![0.0; truth.len()];
    for i in 0..seen.data.len() {
        let t = std::time::Instant::now();
        let step = adapter.observe(seen.data.joints_of(i), seen.data.positions_of(i))?;
        spent += t.elapsed().as_secs_f64();
        steps.push(step);
        let s = adapter.schema();
        for (q, out) in check_q.chunks_exact(n).zip(pred.chunks_exact_mut(m)) {
            s.forward(&mut sws, q, out);
        }
        error_mm.push(crate::schema::eval::ErrorStats::from_positions(&pred, &truth).rmse_mm);
    }
    Ok(Tracked {
        update_us: spent / steps.len().max(1) as f64 * 1e6,
        error_mm,
        steps,
    })
}

/// One observation of a replay: what the adapter did and, with the truth, how far its
/// prediction for that posture was from it before the update (mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Replayed {
    /// What the adapter did with the observation.
    pub step: crate::schema::adapt::AdaptStep,
    /// RMSE over the points (mm) of the adapter's prediction for this posture against the truth,
    /// before the update; `None` without the truth.
    pub error_mm: Option<f64>,
    /// Wall time of the update (µs).
    pub update_us: f64,
}

/// Feed every sample of `data` to the adapter in order; `truth` (as [`Observed::truth`]) scores
/// each prediction before its update.
pub fn replay(
    adapter: &mut crate::schema::adapt::ChainAdapter,
    data: &Dataset,
    truth: Option<&[f64]>,
) -> Result<Vec<Replayed>> {
    let m = data.n_outputs();
    if let Some(t) = truth
        && t.len() != data.len() * m
    {
        return Err(Error::Invalid(format!(
            "the truth holds {} values for {} samples of {m} coordinates",
            t.len(),
            data.len()
        )));
    }
    let mut ws = adapter.schema().workspace();
    let mut pred = vec![0.0; m];
    let mut out = Vec::with_capacity(data.len());
    for i in 0..data.len() {
        let q = data.joints_of(i);
        let error_mm = truth.map(|t| {
            adapter.schema().forward(&mut ws, q, &mut pred);
            crate::schema::eval::ErrorStats::from_positions(&pred, &t[i * m..(i + 1) * m]).rmse_mm
        });
        let t0 = std::time::Instant::now();
        let step = adapter.observe(q, data.positions_of(i))?;
        out.push(Replayed {
            step,
            error_mm,
            update_us: t0.elapsed().as_secs_f64() * 1e6,
        });
    }
    Ok(out)
}
