//! Motor babbling: random joint configurations and the positions of the chosen points, the data a
//! body schema is learnt from.
//!
//! A data set is a CSV file (one header line, then one row per sample: the joint values in chain
//! order, then x, y, z of every point) plus a JSON sidecar `<file>.json` with its provenance.
//! Units: joints in rad (prismatic joints in m), positions in m, in the robot's root frame.
//! Sampling is split into fixed chunks, each with its own ChaCha streams of the seed (one for postures,
//! one for noise), so the file is the same whatever the number of threads.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::kinematics::{Chain, Limits};

/// The format tag written into every data set's sidecar.
pub const FORMAT: &str = "bodyschema-babble/1";

/// Samples per chunk (one RNG stream each).
const CHUNK: usize = 2048;
/// Draws after which a chunk that has kept no posture gives up: its box is out of reach.
const FRUITLESS_DRAWS: u64 = 1_000_000;

/// An axis-aligned box in the root frame (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// Lower corner: the smallest x, y, z (m).
    pub min: [f64; 3],
    /// Upper corner: the largest x, y, z (m).
    pub max: [f64; 3],
}

impl Aabb {
    /// The box from its corners; an error unless every axis is a finite interval with min < max.
    pub fn new(min: [f64; 3], max: [f64; 3]) -> Result<Aabb> {
        for k in 0..3 {
            if !(min[k].is_finite() && max[k].is_finite() && min[k] < max[k]) {
                return Err(Error::Invalid(format!(
                    "workspace box axis {}: [{}, {}] is not a finite interval with min < max",
                    ["x", "y", "z"][k],
                    crate::io::shown(min[k]),
                    crate::io::shown(max[k])
                )));
            }
        }
        Ok(Aabb { min, max })
    }
    /// Whether the point `p` (x, y, z in m) lies in the box, faces included.
    pub fn contains(&self, p: &[f64]) -> bool {
        (0..3).all(|k| p[k] >= self.min[k] && p[k] <= self.max[k])
    }
}

/// How to babble.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BabbleParams {
    /// Postures to record (default 10,000).
    pub samples: usize,
    /// Seed of the ChaCha streams the postures and the noise are drawn from (default 1).
    pub seed: u64,
    /// Standard deviation of Gaussian noise added to every recorded coordinate (mm).
    pub noise_mm: f64,
    /// Keep only configurations whose points (noise-free) all lie in this box.
    pub workspace: Option<Aabb>,
    /// Give up when a chunk needs more than this many draws per accepted sample.
    pub max_draws_per_sample: usize,
    /// Sample each joint in this range instead of its full limits (inside the limits; a range
    /// with min = max holds the joint still).
    #[serde(default)]
    pub ranges: Option<Vec<Limits>>,
}

impl Default for BabbleParams {
    fn default() -> Self {
        BabbleParams {
            samples: 10_000,
            seed: 1,
            noise_mm: 0.0,
            workspace: None,
            max_draws_per_sample: 10_000,
            ranges: None,
        }
    }
}

/// Provenance of a data set (the JSON sidecar).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct DatasetMeta {
    /// The data set format tag, [`FORMAT`].
    pub format: String,
    /// Name of the robot babbled (empty when read from a CSV file without a sidecar).
    pub robot: String,
    /// Name of the kinematic chain babbled (empty when unknown).
    pub chain: String,
    /// Joint names, in chain order: the first columns of the CSV file.
    pub joints: Vec<String>,
    /// Unit of each joint value: `rad` for revolute joints, `m` for prismatic ones.
    pub joint_units: Vec<String>,
    /// Names of the points recorded (the end effector and any others), three columns each.
    pub points: Vec<String>,
    /// Unit of the recorded positions: `m`.
    pub position_unit: String,
    /// Number of samples (rows) in the data set.
    pub samples: usize,
    /// Seed the postures were drawn with, where known.
    pub seed: Option<u64>,
    /// Standard deviation of the Gaussian noise added to every recorded coordinate (mm).
    pub noise_mm: f64,
    /// The box every recorded point was kept inside (m), if babbling was confined to one.
    pub workspace_box_m: Option<Aabb>,
    /// Joint ranges sampled, where narrower than the limits (rad or m).
    #[serde(default)]
    pub joint_ranges: Option<Vec<Limits>>,
    /// Configurations drawn in all (more than `samples` when a box rejects some).
    pub draws: Option<u64>,
    /// The command line that made the data set, where recorded.
    pub command: Option<String>,
    /// Version of bodyschema that wrote the data set.
    pub crate_version: String,
}

/// Joint vectors and point positions, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Provenance: robot, chain, joint and point names, units, seed, noise.
    pub meta: DatasetMeta,
    /// `samples × joints` values.
    pub q: Vec<f64>,
    /// `samples × 3·points` values.
    pub x: Vec<f64>,
}

impl Dataset {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.meta.samples
    }
    /// Whether the data set holds no sample.
    pub fn is_empty(&self) -> bool {
        self.meta.samples == 0
    }
    /// Number of joint values per sample.
    pub fn n_joints(&self) -> usize {
        self.meta.joints.len()
    }
    /// Number of coordinates per sample: 3 per point.
    pub fn n_outputs(&self) -> usize {
        3 * self.meta.points.len()
    }
    /// The joint values of sample `i` (rad, or m for prismatic joints).
    pub fn joints_of(&self, i: usize) -> &[f64] {
        let n = self.n_joints();
        &self.q[i * n..(i + 1) * n]
    }
    /// The recorded positions of sample `i`: x, y, z of every point (m, root frame).
    pub fn positions_of(&self, i: usize) -> &[f64] {
        let n = self.n_outputs();
        &self.x[i * n..(i + 1) * n]
    }

    /// The CSV text: header, then one row per sample.
    pub fn to_csv(&self) -> String {
        let mut s = String::with_capacity(self.len() * (self.n_joints() + self.n_outputs()) * 22);
        let header: Vec<String> = self
            .meta
            .joints
            .iter()
            .cloned()
            .chain(
                self.meta
                    .points
                    .iter()
                    .flat_map(|p| ["x", "y", "z"].map(|a| format!("{p}_{a}"))),
            )
            .collect();
        s.push_str(&header.join(","));
        s.push('\n');
        for i in 0..self.len() {
            let row = self.joints_of(i).iter().chain(self.positions_of(i));
            for (k, v) in row.enumerate() {
                if k > 0 {
                    s.push(',');
                }
                // Display prints the shortest text that parses back to the same f64.
                let _ = write!(s, "{v}");
            }
            s.push('\n');
        }
        s
    }

    /// Write `path` (CSV) and `path.json` (provenance), each atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        crate::io::write_atomic(path, self.to_csv().as_bytes())?;
        if crate::io::is_stream(path) {
            return Ok(());
        }
        let meta = serde_json::to_string_pretty(&self.meta).expect("metadata serialises");
        crate::io::write_atomic(&sidecar(path), meta.as_bytes())
    }

    /// Read a data set. With a sidecar, its metadata is used and checked against the header;
    /// without one, columns named `<point>_x, <point>_y, <point>_z` at the end are the points and
    /// the columns before them the joints.
    pub fn read(path: &Path) -> Result<Dataset> {
        let file = path.display().to_string();
        let text = crate::io::read_text(path, crate::io::DATA_LIMIT, "data set")?;
        let bad = |line: usize, message: String| Error::Dataset {
            file: file.clone(),
            line,
            message,
        };
        // A byte-order mark (spreadsheets write one) is not part of the first column's name.
        let mut lines = text.strip_prefix('\u{feff}').unwrap_or(&text).lines();
        let header = read_header(lines.next(), &bad)?;
        let side = sidecar(path);
        let mut meta = if side.exists() {
            sidecar_meta(&side, &header, &bad)?
        } else {
            infer_meta(&header).map_err(|m| bad(1, m))?
        };
        let (q, x) = read_rows(lines, &header, meta.joints.len(), &bad)?;
        let samples = q.len() / meta.joints.len().max(1);
        if meta.samples != samples {
            if side.exists() {
                return Err(bad(
                    0,
                    format!(
                        "{} says {} samples, the file has {samples} (truncated?)",
                        side.display(),
                        meta.samples
                    ),
                ));
            }
            meta.samples = samples;
        }
        Ok(Dataset { meta, q, x })
    }
}

/// The column names of a data set's header line, each named once.
fn read_header<'t>(
    line: Option<&'t str>,
    bad: &dyn Fn(usize, String) -> Error,
) -> Result<Vec<&'t str>> {
    let header: Vec<&str> = line
        .ok_or_else(|| bad(1, "the file is empty (no header line)".into()))?
        .split(',')
        .map(str::trim)
        .collect();
    let mut seen = std::collections::HashSet::with_capacity(header.len());
    for (i, name) in header.iter().enumerate() {
        if name.is_empty() {
            return Err(bad(1, format!("column {} has no name", i + 1)));
        }
        if !seen.insert(*name) {
            return Err(bad(
                1,
                format!("column '{name}' appears twice in the header"),
            ));
        }
    }
    Ok(header)
}

/// The metadata of a data set's sidecar, checked to name the header's columns in order.
fn sidecar_meta(
    side: &Path,
    header: &[&str],
    bad: &dyn Fn(usize, String) -> Error,
) -> Result<DatasetMeta> {
    let t = crate::io::read_text(side, crate::io::SETTINGS_LIMIT, "data set sidecar")?;
    let m: DatasetMeta = serde_json::from_str(&t).map_err(|e| Error::Dataset {
        file: side.display().to_string(),
        line: e.line(),
        message: e.to_string(),
    })?;
    m.validate().map_err(|message| bad_side(side, message))?;
    let expected = m.joints.len() + 3 * m.points.len();
    if header.len() != expected {
        return Err(bad(
            1,
            format!(
                "header has {} columns but {} lists {} joints and {} points ({expected} columns)",
                header.len(),
                side.display(),
                m.joints.len(),
                m.points.len()
            ),
        ));
    }
    let named = m.joints.iter().cloned().chain(
        m.points
            .iter()
            .flat_map(|p| ["x", "y", "z"].map(|a| format!("{p}_{a}"))),
    );
    for (i, (col, want)) in header.iter().zip(named).enumerate() {
        if *col != want {
            return Err(bad(
                1,
                format!(
                    "column {} is '{col}', but {} makes it '{want}'",
                    i + 1,
                    side.display()
                ),
            ));
        }
    }
    Ok(m)
}

/// The rows after the header: the first `nj` values of each the joints, the rest the points;
/// every value a finite number and every row as wide as the header.
fn read_rows<'t>(
    lines: impl Iterator<Item = &'t str>,
    header: &[&str],
    nj: usize,
    bad: &dyn Fn(usize, String) -> Error,
) -> Result<(Vec<f64>, Vec<f64>)> {
    let width = header.len();
    let mut q = Vec::new();
    let mut x = Vec::new();
    for (k, line) in lines.enumerate() {
        let ln = k + 2;
        if line.trim().is_empty() {
            continue;
        }
        let mut n = 0;
        for (c, cell) in line.split(',').enumerate() {
            let v: f64 = cell.trim().parse().map_err(|_| {
                bad(
                    ln,
                    format!(
                        "column '{}': '{cell}' is not a number",
                        header.get(c).unwrap_or(&"?")
                    ),
                )
            })?;
            if !v.is_finite() {
                return Err(bad(
                    ln,
                    format!(
                        "column '{}': {v} is not finite",
                        header.get(c).unwrap_or(&"?")
                    ),
                ));
            }
            if c < nj {
                q.push(v)
            } else {
                x.push(v)
            }
            n += 1;
        }
        if n != width {
            return Err(bad(
                ln,
                format!("{n} values, the header has {width} columns"),
            ));
        }
    }
    Ok((q, x))
}

fn bad_side(side: &Path, message: String) -> Error {
    Error::Dataset {
        file: side.display().to_string(),
        line: 0,
        message,
    }
}

impl DatasetMeta {
    /// Checks what a reader relies on: the format tag, a unit per joint (`rad` or `m`), positions
    /// in `m`, finite noise, and finite joint ranges (min ≤ max) and box, which say where a
    /// schema learnt from the data is trusted. The message names the field.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.format != FORMAT {
            return Err(format!("format: '{}' is not {FORMAT}", self.format));
        }
        if self.joint_units.len() != self.joints.len() {
            return Err(format!(
                "joint_units: {} units for {} joints",
                self.joint_units.len(),
                self.joints.len()
            ));
        }
        if let Some((i, u)) = self
            .joint_units
            .iter()
            .enumerate()
            .find(|(_, u)| !matches!(u.as_str(), "rad" | "m"))
        {
            return Err(format!("joint_units[{i}]: '{u}' is not rad or m"));
        }
        if self.position_unit != "m" {
            return Err(format!(
                "position_unit: '{}' is not m (positions are read in metres)",
                self.position_unit
            ));
        }
        if !(self.noise_mm.is_finite() && self.noise_mm >= 0.0) {
            return Err(format!(
                "noise_mm: {} is not a finite noise ≥ 0",
                self.noise_mm
            ));
        }
        if let Some(r) = &self.joint_ranges {
            if r.len() != self.joints.len() {
                return Err(format!(
                    "joint_ranges: {} ranges for {} joints",
                    r.len(),
                    self.joints.len()
                ));
            }
            if let Some((i, l)) = r
                .iter()
                .enumerate()
                .find(|(_, l)| !(l.min.is_finite() && l.max.is_finite() && l.min <= l.max))
            {
                return Err(format!(
                    "joint_ranges[{i}]: [{}, {}] is not a finite range",
                    l.min, l.max
                ));
            }
        }
        if let Some(b) = &self.workspace_box_m {
            Aabb::new(b.min, b.max).map_err(|e| format!("workspace_box_m: {e}"))?;
        }
        Ok(())
    }
}

/// Sidecar metadata path: `<file>.json`.
pub fn sidecar(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".json");
    PathBuf::from(s)
}

fn infer_meta(header: &[&str]) -> Result<DatasetMeta, String> {
    let mut end = header.len();
    let mut points = Vec::new();
    while end >= 3 {
        let (a, b, c) = (header[end - 3], header[end - 2], header[end - 1]);
        match (
            a.strip_suffix("_x"),
            b.strip_suffix("_y"),
            c.strip_suffix("_z"),
        ) {
            (Some(p), Some(q), Some(r)) if p == q && q == r => {
                points.push(p.to_string());
                end -= 3;
            }
            _ => break,
        }
    }
    points.reverse();
    if points.is_empty() || end == 0 {
        return Err(
            "cannot tell joints from points: the header must end with <point>_x,<point>_y,<point>_z columns after the joint columns"
                .into(),
        );
    }
    let joints: Vec<String> = header[..end].iter().map(|s| s.to_string()).collect();
    Ok(DatasetMeta {
        format: FORMAT.into(),
        robot: String::new(),
        chain: String::new(),
        joint_units: vec!["rad".into(); joints.len()],
        joints,
        points,
        position_unit: "m".into(),
        samples: 0,
        seed: None,
        noise_mm: 0.0,
        workspace_box_m: None,
        joint_ranges: None,
        draws: None,
        command: None,
        crate_version: env!("CARGO_PKG_VERSION").into(),
    })
}

/// Parses per-joint babbling ranges in degrees (mm for prismatic joints): one comma-separated
/// entry per joint of `chain`, `MIN:MAX` or `full`.
pub fn parse_ranges_deg(spec: &str, chain: &Chain) -> Result<Vec<Limits>> {
    let names: Vec<&str> = chain.joint_names().collect();
    let parts: Vec<&str> = spec.split(',').map(str::trim).collect();
    if parts.len() != names.len() {
        return Err(Error::Invalid(format!(
            "ranges '{spec}': {} entries for the {} joints of chain '{}' ({})",
            parts.len(),
            names.len(),
            chain.name(),
            names.join(", ")
        )));
    }
    let limits = chain.limits();
    let model = chain.model();
    parts
        .iter()
        .zip(&names)
        .zip(&limits)
        .map(|((p, name), lim)| {
            if *p == "full" {
                return Ok(*lim);
            }
            let rotational = model.joints[model.joint_index(name)?].kind.is_rotational();
            let unit = if rotational { 1f64.to_radians() } else { 1e-3 };
            let (a, b) = p.split_once(':').ok_or_else(|| {
                Error::Invalid(format!(
                    "ranges: '{p}' for joint '{name}' is not MIN:MAX or full"
                ))
            })?;
            let parse = |v: &str| {
                v.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| {
                        Error::Invalid(format!(
                            "ranges: '{v}' for joint '{name}' is not a finite number"
                        ))
                    })
            };
            Ok(Limits {
                min: parse(a)? * unit,
                max: parse(b)? * unit,
            })
        })
        .collect()
}

/// The largest data set babbling holds in memory (bytes of joint values and positions).
pub const MAX_DATA_BYTES: u64 = 8 << 30;

/// Babble `params.samples` configurations of `chain` and record its points.
pub fn babble(chain: &Chain, params: &BabbleParams) -> Result<Dataset> {
    if !(params.noise_mm.is_finite() && params.noise_mm >= 0.0) {
        return Err(Error::Invalid(format!(
            "noise {} mm must be a finite number >= 0",
            crate::io::shown(params.noise_mm)
        )));
    }
    let dof = chain.dof();
    let nout = chain.n_outputs();
    // The data set is held in memory: refuse a size that cannot be, before allocating it.
    let bytes = (params.samples as u128) * ((dof + nout) as u128) * 8;
    if bytes > MAX_DATA_BYTES as u128 {
        return Err(Error::Invalid(format!(
            "{} samples of {dof} joints and {nout} coordinates would take {:.1} GiB in memory; \
             at most {} GiB",
            params.samples,
            bytes as f64 / (1u64 << 30) as f64,
            MAX_DATA_BYTES >> 30
        )));
    }
    let limits = babbling_limits(chain, params)?;
    // The whole data set is taken at once, and a refusal (a memory limit) is an error, not an
    // abort; each chunk then fills its own part.
    let mut q: Vec<f64> = Vec::new();
    let mut x: Vec<f64> = Vec::new();
    q.try_reserve_exact(params.samples * dof)
        .and_then(|_| x.try_reserve_exact(params.samples * nout))
        .map_err(|_| {
            Error::Invalid(format!(
                "{} samples need {:.2} GiB of memory, which the system refused",
                params.samples,
                bytes as f64 / (1u64 << 30) as f64
            ))
        })?;
    q.resize(params.samples * dof, 0.0);
    x.resize(params.samples * nout, 0.0);
    let draws: Vec<u64> = q
        .par_chunks_mut(CHUNK * dof)
        .zip(x.par_chunks_mut(CHUNK * nout))
        .enumerate()
        .map(|(k, (qs, xs))| babble_chunk(chain, params, &limits, k, qs, xs))
        .collect::<Result<_>>()?;
    let draws: u64 = draws.iter().sum();
    let meta = babbled_meta(chain, params, draws);
    Ok(Dataset { meta, q, x })
}

/// The joint ranges babbled in: the chain's limits, or the ranges given, each checked to be an
/// interval inside its joint's limits.
fn babbling_limits(chain: &Chain, params: &BabbleParams) -> Result<Vec<Limits>> {
    let dof = chain.dof();
    let Some(r) = &params.ranges else {
        return Ok(chain.limits());
    };
    let names: Vec<&str> = chain.joint_names().collect();
    if r.len() != dof {
        return Err(Error::Invalid(format!(
            "babbling ranges: {} given for the {dof} joints of chain '{}' ({})",
            r.len(),
            chain.name(),
            names.join(", ")
        )));
    }
    for ((range, lim), name) in r.iter().zip(chain.limits()).zip(&names) {
        let ok = range.min.is_finite()
            && range.max.is_finite()
            && range.min <= range.max
            && range.min >= lim.min
            && range.max <= lim.max;
        if !ok {
            return Err(Error::Invalid(format!(
                "babbling range of joint '{name}' [{}, {}] is not an interval inside its \
                 limits [{}, {}]",
                range.min, range.max, lim.min, lim.max
            )));
        }
    }
    Ok(r.clone())
}

/// Fills chunk `k` of the data set (`qs`, `xs`) with postures drawn in `limits` whose points
/// all lie in the workspace box; returns the draws it took.
fn babble_chunk(
    chain: &Chain,
    params: &BabbleParams,
    limits: &[Limits],
    k: usize,
    qs: &mut [f64],
    xs: &mut [f64],
) -> Result<u64> {
    let (dof, nout) = (chain.dof(), chain.n_outputs());
    let sigma = params.noise_mm * 1e-3;
    let want = qs.len() / dof;
    // Postures and noise from separate streams: adding noise does not change the postures.
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    rng.set_stream(2 * k as u64);
    let mut noise_rng = ChaCha8Rng::seed_from_u64(params.seed);
    noise_rng.set_stream(2 * k as u64 + 1);
    let mut ws = chain.workspace();
    let mut q = vec![0.0; dof];
    let mut x = vec![0.0; nout];
    let mut draws = 0u64;
    let mut kept = 0;
    let max_draws = (params.max_draws_per_sample.max(1) * want) as u64;
    while kept < want {
        // A box no draw has reached in a million is not worth the whole budget.
        if draws >= max_draws || (kept == 0 && draws >= FRUITLESS_DRAWS) {
            return Err(Error::Invalid(format!(
                "only {kept} of {draws} configurations put every point of chain '{}' \
                 ({}) inside the workspace box {:?} m; is the box reachable by all of them?",
                chain.name(),
                chain.point_names().collect::<Vec<_>>().join(", "),
                params.workspace.expect("only a box rejects")
            )));
        }
        draws += 1;
        for (v, l) in q.iter_mut().zip(limits) {
            *v = l.min + l.span() * rng.random::<f64>();
        }
        chain.positions(&mut ws, &q, &mut x)?;
        if let Some(b) = &params.workspace
            && !x.chunks(3).all(|p| b.contains(p))
        {
            continue;
        }
        qs[kept * dof..(kept + 1) * dof].copy_from_slice(&q);
        for (out, &v) in xs[kept * nout..(kept + 1) * nout].iter_mut().zip(&x) {
            *out = if sigma > 0.0 {
                let n: f64 = noise_rng.sample(StandardNormal);
                v + sigma * n
            } else {
                v
            };
        }
        kept += 1;
    }
    Ok(draws)
}

/// The provenance of a babbled data set.
pub(crate) fn babbled_meta(chain: &Chain, params: &BabbleParams, draws: u64) -> DatasetMeta {
    let model = chain.model();
    DatasetMeta {
        format: FORMAT.into(),
        robot: model.name.clone(),
        chain: chain.name().to_string(),
        joints: chain.joint_names().map(String::from).collect(),
        joint_units: chain
            .joint_indices()
            .iter()
            .map(|&j| model.joints[j].kind.unit().to_string())
            .collect(),
        points: chain.point_names().map(String::from).collect(),
        position_unit: "m".into(),
        samples: params.samples,
        seed: Some(params.seed),
        noise_mm: params.noise_mm,
        workspace_box_m: params.workspace,
        joint_ranges: params.ranges.clone(),
        draws: Some(draws),
        command: None,
        crate_version: env!("CARGO_PKG_VERSION").into(),
    }
}
