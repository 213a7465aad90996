//! `bodyschema router`: a Zenoh router (Zenoh's own, the session `zenohd` runs, without its
//! plugins) for a fleet over several machines: instances (`serve --mode client --connect`) and
//! clients connect to it, and it routes queries, replies, observations and liveliness between
//! them. Several routers connect to each other with `--connect`.

use std::sync::mpsc;

use anyhow::Context;
use zenoh::Wait;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub zenoh: super::serve::ZenohArgs,
    /// With --tls-root-ca: the service prefix whose keys the access control covers (default
    /// bodyschema/icub).
    #[arg(long, value_name = "KEY", default_value = "bodyschema/icub")]
    pub prefix: String,
    #[command(flatten)]
    pub trust: super::serve::TrustArgs,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.zenoh.mode.is_some() {
        anyhow::bail!("--mode: a router is a router; give --mode to serve");
    }
    if a.zenoh.listen.is_empty() && a.zenoh.zenoh_config.is_none() {
        anyhow::bail!("router: give --listen ENDPOINT (e.g. tcp/0.0.0.0:7447)");
    }
    let mut c = a.zenoh.config()?;
    c.insert_json5("mode", "\"router\"")
        .map_err(|e| anyhow::anyhow!("zenoh mode router: {e}"))?;
    if let Some(t) = a.trust.trust() {
        bodyschema::service::server::check_prefix(&a.prefix)?;
        t.apply(&mut c, &a.prefix)?;
    }
    let session = zenoh::open(c)
        .wait()
        .map_err(|e| anyhow::anyhow!("zenoh router: {e}"))?;
    let (tx, rx) = mpsc::channel();
    ctrlc::set_handler(move || {
        let _ = tx.send(());
    })
    .context("installing the SIGINT/SIGTERM handler")?;
    eprintln!(
        "router {} listening on {}; Ctrl-C stops",
        session.zid(),
        a.zenoh.listen.join(", ")
    );
    rx.recv().ok();
    session
        .close()
        .wait()
        .map_err(|e| anyhow::anyhow!("closing the router: {e}"))?;
    Ok(())
}
