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
    /// Output CSV file; its provenance goes to FILE.json.
    #[arg(long, short)]
    pub out: PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<()> {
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
        "{} samples of {} / {} ({} joints -> {}) in {:.2} s ({} draws), written in {:.2} s to {} (+ .json)",
        data.len(),
        data.meta.robot,
        data.meta.chain,
        data.n_joints(),
        data.meta.points.join(","),
        sampled.as_secs_f64(),
        data.meta.draws.unwrap_or(0),
        (t.elapsed() - sampled).as_secs_f64(),
        a.out.display()
    );
    Ok(())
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
