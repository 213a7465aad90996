use std::path::PathBuf;
use std::time::Instant;

use anyhow::bail;
use bodyschema::babble::{Aabb, BabbleParams, babble};

use super::robot::RobotArgs;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub robot: RobotArgs,
    /// Number of samples to record.
    #[arg(long, default_value_t = 10_000)]
    pub samples: usize,
    /// Random seed (the same seed writes the same file).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Standard deviation of Gaussian sensor noise on every recorded coordinate (mm).
    #[arg(long, default_value_t = 0.0)]
    pub noise_mm: f64,
    #[command(flatten)]
    pub workspace: BoxArgs,
    #[command(flatten)]
    pub ranges: RangeArgs,
    /// Babble a real body, not its description: a TOML file of the description and its
    /// deviations (zero offsets, origin errors, a tool, sag; see `observe::real_body`). The robot
    /// and chain come from the file.
    #[arg(long, value_name = "BODY.toml")]
    pub real: Option<PathBuf>,
    /// Record what a camera sees (pose error, noise, outliers, dropped frames; see
    /// `observe::camera`) instead of the true positions. The truth goes to FILE.truth.csv.
    #[arg(long, value_name = "CAMERA.toml")]
    pub camera: Option<PathBuf>,
    /// Choose the looks (with --real or --camera): a few babbled, then each batch where the
    /// schema fitted so far is least sure over the ranges (`observe::active`); --samples looks
    /// in all, a dropped frame counted. Learn from the file with `train --chain`.
    #[arg(long)]
    pub active: bool,
    /// Looks chosen per batch with --active.
    #[arg(long, default_value_t = 5, value_name = "N")]
    pub batch: usize,
    /// With --active: the description's prior for the fits that choose the looks.
    #[command(flatten)]
    pub tolerance: ToleranceArgs,
    /// Output CSV file; its provenance goes to FILE.json.
    #[arg(long, short)]
    pub out: PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.tolerance.given() && !a.active {
        bail!(
            "--tolerance-* are the prior of the fits that choose the looks: give --active (and \
             the same flags to `train --kind chain`)"
        );
    }
    if a.real.is_some() || a.camera.is_some() {
        return observed(a);
    }
    if a.active {
        bail!(
            "--active chooses where to look at a real body: give --real BODY.toml or --camera CAMERA.toml"
        );
    }
    let chain = a.robot.chain()?;
    let workspace = a.workspace.aabb()?;
    if a.samples == 0 {
        bail!("--samples must be at least 1");
    }
    let params = BabbleParams {
        samples: a.samples,
        seed: a.seed,
        noise_mm: a.noise_mm,
        workspace,
        ranges: a.ranges.ranges(&chain)?,
        ..BabbleParams::default()
    };
    let t = Instant::now();
    let mut data = babble(&chain, &params)?;
    let sampled = t.elapsed();
    data.meta.command = Some(super::command_line());
    data.write(&a.out)?;
    println!(
        "{} samples of {} / {} ({} joints -> {}) in {:.2} s ({} draws), written in {:.2} s to {}{}",
        data.len(),
        data.meta.robot,
        data.meta.chain,
        data.n_joints(),
        data.meta.points.join(","),
        sampled.as_secs_f64(),
        data.meta.draws.unwrap_or(0),
        (t.elapsed() - sampled).as_secs_f64(),
        a.out.display(),
        if bodyschema::io::is_stream(&a.out) {
            ""
        } else {
            " (+ .json)"
        }
    );
    Ok(())
}

/// Babble a real body through a camera: joint readings and seen positions, the truth apart.
fn observed(a: Args) -> anyhow::Result<()> {
    use bodyschema::observe::{babble_seen, camera::Camera, real_body::RealBody, truth_sidecar};
    if a.noise_mm != 0.0 {
        bail!(
            "--noise-mm is the description's sensor noise; with --camera give noise_mm in the camera file"
        );
    }
    if !a.workspace.box_mm.is_empty() {
        bail!(
            "--box-mm keeps points in a box of the true body; it cannot be used with --real or --camera"
        );
    }
    if a.samples == 0 {
        bail!("--samples must be at least 1");
    }
    let body = match &a.real {
        Some(f) => {
            if a.robot.robot.is_some() || a.robot.urdf.is_some() {
                bail!(
                    "--real {} names the robot; leave out the robot arguments",
                    f.display()
                );
            }
            RealBody::load(f)?
        }
        None => RealBody::nominal(&a.robot.chain()?),
    };
    let camera = match &a.camera {
        Some(f) => Camera::load(f)?,
        None => Camera::perfect(),
    };
    let t = Instant::now();
    let ranges = a.ranges.ranges(&body.nominal)?;
    let mut seen = if a.active {
        looked(&a, &body, &camera, ranges)?
    } else {
        babble_seen(&body, &camera, a.samples, a.seed, ranges)?
    };
    seen.data.meta.command = Some(super::command_line());
    seen.write(&a.out)?;
    println!(
        "{} frames of the real {} / {} seen ({} dropped, {} wrong detections) in {:.2} s: {} (+ .json; truth in {})",
        a.samples,
        seen.data.meta.robot,
        seen.data.meta.chain,
        seen.dropped,
        seen.outlier.iter().filter(|o| **o).count(),
        t.elapsed().as_secs_f64(),
        a.out.display(),
        truth_sidecar(&a.out).display()
    );
    Ok(())
}

/// Looks chosen where the schema is least sure, with each checkpoint's progress on stderr.
fn looked(
    a: &Args,
    body: &bodyschema::observe::real_body::RealBody,
    camera: &bodyschema::observe::camera::Camera,
    ranges: Option<Vec<bodyschema::kinematics::Limits>>,
) -> anyhow::Result<bodyschema::observe::Observed> {
    use bodyschema::observe::active::LookParams;
    use bodyschema::observe::looking::{Choice, LookingParams, learn_by_looking};
    if a.samples > 100_000 {
        bail!(
            "--samples {} with --active: give at most 100000 looks",
            a.samples
        );
    }
    if a.batch == 0 || a.batch > 1000 {
        bail!("--batch {}: give 1 to 1000 looks per batch", a.batch);
    }
    let initial = LookingParams::default_initial(&body.nominal)?;
    if a.samples < initial {
        bail!(
            "--samples {} with --active: a first fit of the schema needs at least {initial} looks",
            a.samples
        );
    }
    let mut checkpoints: Vec<usize> = (1..)
        .map(|k| k * 25)
        .take_while(|&k| k < a.samples)
        .filter(|&k| k >= initial)
        .collect();
    checkpoints.push(a.samples);
    let look = LookParams {
        seed: a.seed,
        ..LookParams::default()
    };
    let params = LookingParams {
        batch: a.batch,
        ranges,
        prior: a.tolerance.tolerance()?,
        ..LookingParams::new(initial, Choice::Active(look), a.seed)
    };
    let run = learn_by_looking(body, camera, &checkpoints, &params)?;
    for c in &run.checkpoints {
        let o = c.posterior.observability();
        eprintln!(
            "{} looks: noise {:.2} mm per axis, {} of {} numbers identified, {:.1} ms to choose a look",
            c.looks,
            c.posterior.noise_m() * 1e3,
            o.rank,
            o.numbers,
            c.plan_ms_per_look
        );
    }
    Ok(run.observed)
}

/// How far the robot may be from its description, as its user states it (1σ per joint): the
/// chain fits are then MAP under the description's prior, the camera's pose and the tool free.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ToleranceArgs {
    /// Prior: a rotating joint's encoder zero offset, 1σ (deg).
    #[arg(long, value_name = "DEG")]
    pub tolerance_zero_deg: Option<f64>,
    /// Prior: a sliding joint's encoder zero offset, 1σ (mm).
    #[arg(long, value_name = "MM")]
    pub tolerance_zero_mm: Option<f64>,
    /// Prior: a joint origin's translation per axis, 1σ (mm).
    #[arg(long, value_name = "MM")]
    pub tolerance_origin_mm: Option<f64>,
    /// Prior: a joint origin's rotation per axis, 1σ (deg).
    #[arg(long, value_name = "DEG")]
    pub tolerance_origin_deg: Option<f64>,
}

impl ToleranceArgs {
    /// The flags given, as a tolerance (none when no flag is given; a flag not given is 0).
    pub fn tolerance(&self) -> anyhow::Result<Option<bodyschema::schema::prior::Tolerance>> {
        let flags = [
            ("--tolerance-zero-deg", self.tolerance_zero_deg),
            ("--tolerance-zero-mm", self.tolerance_zero_mm),
            ("--tolerance-origin-mm", self.tolerance_origin_mm),
            ("--tolerance-origin-deg", self.tolerance_origin_deg),
        ];
        if flags.iter().all(|(_, v)| v.is_none()) {
            return Ok(None);
        }
        for (flag, v) in flags {
            if let Some(v) = v
                && !(v.is_finite() && (0.0..=1000.0).contains(&v))
            {
                bail!("{flag} {v}: give a tolerance in [0, 1000]");
            }
        }
        let t = bodyschema::schema::prior::Tolerance {
            zero_offset_deg: self.tolerance_zero_deg.unwrap_or(0.0),
            zero_offset_mm: self.tolerance_zero_mm.unwrap_or(0.0),
            origin_mm: self.tolerance_origin_mm.unwrap_or(0.0),
            origin_deg: self.tolerance_origin_deg.unwrap_or(0.0),
        };
        if let Err(e) = t.validate() {
            bail!("--tolerance-*: {e}");
        }
        Ok(Some(t))
    }

    /// Whether any flag is given.
    pub fn given(&self) -> bool {
        self.tolerance_zero_deg.is_some()
            || self.tolerance_zero_mm.is_some()
            || self.tolerance_origin_mm.is_some()
            || self.tolerance_origin_deg.is_some()
    }
}

/// A workspace box on the command line.
#[derive(clap::Args, Debug, Clone)]
pub struct RangeArgs {
    /// Babble each joint in a sub-range (deg; mm for prismatic joints): one comma-separated entry
    /// per joint, MIN:MAX or full, e.g. -60:60,full,full,-90:90,full,0:0.
    #[arg(long, allow_hyphen_values = true, value_name = "RANGES")]
    pub ranges_deg: Option<String>,
}

impl RangeArgs {
    pub fn ranges(
        &self,
        chain: &bodyschema::kinematics::Chain,
    ) -> anyhow::Result<Option<Vec<bodyschema::kinematics::Limits>>> {
        Ok(self
            .ranges_deg
            .as_deref()
            .map(|r| bodyschema::babble::parse_ranges_deg(r, chain))
            .transpose()?)
    }
}

#[derive(clap::Args, Debug, Clone)]
pub struct BoxArgs {
    /// Keep only postures whose points all lie in this box of the root frame (mm):
    /// xmin,xmax,ymin,ymax,zmin,zmax.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        value_name = "MM"
    )]
    pub box_mm: Vec<f64>,
}

impl BoxArgs {
    /// The box in metres, if one was given.
    pub fn aabb(&self) -> anyhow::Result<Option<Aabb>> {
        let v = &self.box_mm;
        match v.len() {
            0 => Ok(None),
            6 => {
                let b: Vec<f64> = v.iter().map(|v| v * 1e-3).collect();
                Ok(Some(Aabb::new([b[0], b[2], b[4]], [b[1], b[3], b[5]])?))
            }
            n => bail!("--box-mm takes 6 values (xmin,xmax,ymin,ymax,zmin,zmax), got {n}"),
        }
    }
}
