//! A batch of reaches from Rust, timed: the baseline the Python package's `Body.reach` is
//! measured against (`python/bench/reach_speed.py`).
//!
//! `cargo run --release --example reach_batch -- TARGETS.csv [--exact] [--repeat N]
//! [--robot NAME | --urdf FILE BASE TIP]`; the CSV has a header and x,y,z in metres. Prints one
//! JSON line: targets, reached, and the seconds of each repetition.

use std::time::Instant;

use anyhow::{Context, bail};
use bodyschema::body::Body;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let file = args.first().context("give a targets CSV (x,y,z in m)")?;
    let flag = |name: &str| args.iter().position(|a| a == name);
    let value = |name: &str, k: usize| flag(name).and_then(|i| args.get(i + k)).cloned();
    let repeat: usize = value("--repeat", 1).map_or(Ok(3), |v| v.parse())?;
    let mut b = match flag("--urdf") {
        Some(_) => Body::urdf(
            value("--urdf", 1).context("--urdf FILE BASE TIP")?,
            &value("--urdf", 2).context("--urdf FILE BASE TIP")?,
            &value("--urdf", 3).context("--urdf FILE BASE TIP")?,
        ),
        None => Body::builtin(&value("--robot", 1).unwrap_or_else(|| "icub".into())),
    };
    b = if flag("--exact").is_some() {
        b.exact()
    } else {
        b.shipped()
    };
    let body = b.build()?;
    let text = std::fs::read_to_string(file).with_context(|| file.clone())?;
    let mut targets = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let v: Vec<f64> = line
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("{file}, line {}", i + 1))?;
        let [x, y, z] = v[..] else {
            bail!("{file}, line {}: x,y,z expected", i + 1)
        };
        targets.push([x, y, z]);
    }
    let mut seconds = Vec::new();
    let mut reached = 0;
    for _ in 0..repeat {
        let t = Instant::now();
        let r = body.reach_many(&targets)?;
        seconds.push(t.elapsed().as_secs_f64());
        reached = r.iter().filter(|r| r.reached()).count();
    }
    println!(
        "{}",
        serde_json::json!({"targets": targets.len(), "reached": reached, "seconds": seconds})
    );
    Ok(())
}
