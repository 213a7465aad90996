use std::path::PathBuf;

use anyhow::bail;
use bodyschema::report::ReportDir;
use bodyschema::report::schema_tables::{self, SchemaReportConfig};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// table1 (five draws, with Fig. 4) or table2 (training-set sizes).
    pub which: String,
    /// icub (the paper's 10-DoF arm + torso) or staubli-tx90l.
    #[arg(long, default_value = "icub")]
    pub robot: String,
    /// Output folder.
    #[arg(long, default_value = "reports")]
    pub out: PathBuf,
    /// Minutes per training run (default 14).
    #[arg(long)]
    pub time_limit_min: Option<f64>,
    /// Number of random draws (Table 1).
    #[arg(long)]
    pub draws: Option<usize>,
    /// Hidden layer sizes (default: the paper's).
    #[arg(long, value_delimiter = ',')]
    pub hidden: Vec<usize>,
    /// Small sizes (seconds), to check the pipeline.
    #[arg(long)]
    pub quick: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let mut cfg = match a.robot.as_str() {
        "icub" => SchemaReportConfig::icub(),
        "staubli-tx90l" => SchemaReportConfig::tx90l(),
        r => bail!("no schema report for robot '{r}' (icub, staubli-tx90l)"),
    };
    if a.quick {
        cfg = cfg.quick();
    }
    if let Some(m) = a.time_limit_min {
        cfg.params.time_limit_s = Some(m * 60.0);
    }
    if let Some(d) = a.draws {
        cfg.draws = d;
    }
    if !a.hidden.is_empty() {
        cfg.hidden = a.hidden.clone();
    }
    let dir = ReportDir::create(&a.out.join(format!("schema-{}", a.robot)))?;
    let command = super::command_line();
    let mut log = |s: &str| eprintln!("{s}");
    match a.which.as_str() {
        "table1" => {
            schema_tables::table1(&cfg, &dir, &command, &mut log)?;
        }
        "table2" => {
            schema_tables::table2(&cfg, &dir, &command, &mut log)?;
        }
        w => bail!("unknown report '{w}' (table1, table2)"),
    }
    println!("wrote {}", dir.dir.display());
    Ok(())
}
