//! Subcommands. Each parses its arguments, calls the library and prints; no algorithm lives here.

mod adapt;
mod babble;
mod demo;
mod eval_schema;
mod fk;
#[cfg(feature = "service")]
mod fleet;
mod reach;
mod report;
mod robot;
mod robots;
#[cfg(feature = "ros2")]
mod ros2;
#[cfg(feature = "service")]
mod router;
#[cfg(feature = "service")]
mod serve;
mod task;
mod train;
mod view;
mod world;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "bodyschema",
    version,
    about = "A learnt neural body schema for robots, moved by the Passive Motion Paradigm",
    long_about = None
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

// Parsed once per process: the size of the largest variant does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand, Debug)]
pub enum Command {
    /// List the built-in robots: chains, degrees of freedom, joint limits.
    Robots(robots::Args),
    /// Forward kinematics: positions of a chain's points for one joint vector.
    Fk(fk::Args),
    /// Motor babbling: random postures and the positions they give, written as a CSV data set.
    Babble(babble::Args),
    /// Learn a body schema (network) from babbling, by Levenberg-Marquardt or Adam.
    Train(train::Args),
    /// Follow a changing body online: replay observations through a chain schema, one at a time.
    Adapt(adapt::Args),
    /// Accuracy of a schema against the true kinematics on fresh samples.
    EvalSchema(eval_schema::Args),
    /// Reach: relax the body (learnt schema or exact kinematics) to one target or a CSV of targets.
    Reach(reach::Args),
    /// Regenerate the paper's tables and figures (Markdown + CSV + SVG).
    Report(report::Args),
    /// Serve reach, imagine, fk and info over Zenoh; follow joint_states; stream trajectories.
    #[cfg(feature = "service")]
    Serve(serve::Args),
    /// Serve over Zenoh (not in this build: it says how to build it with `--features service`).
    #[cfg(not(feature = "service"))]
    #[command(disable_help_flag = true)]
    Serve(Unbuilt),
    /// A Zenoh router for a fleet spread over machines: instances and clients connect to it.
    #[cfg(feature = "service")]
    Router(router::Args),
    /// A Zenoh router (not in this build: it says how to build it with `--features service`).
    #[cfg(not(feature = "service"))]
    #[command(disable_help_flag = true)]
    Router(Unbuilt),
    /// Reach queries per second and latency percentiles of the service (1, 4, 16 clients).
    #[cfg(feature = "service")]
    BenchService(serve::BenchArgs),
    /// The service's benchmark (not in this build: it says how to build it with `--features
    /// service`).
    #[cfg(not(feature = "service"))]
    #[command(disable_help_flag = true)]
    BenchService(Unbuilt),
    /// A ROS 2 node: /joint_states and goals in, /bodyschema/joint_trajectory out (pure-Rust DDS;
    /// ROS_DOMAIN_ID honoured).
    #[cfg(feature = "ros2")]
    Ros2(ros2::Args),
    /// A ROS 2 node (not in this build: it says how to build it with `--features ros2`).
    #[cfg(not(feature = "ros2"))]
    #[command(disable_help_flag = true)]
    Ros2(Unbuilt),
    /// The fuse-box assembly on a scene (TOML or built in), once or over random layouts.
    Task(task::Args),
    /// The main demo on the built-in iCub (no download, no file to prepare).
    Demo(demo::Args),
    /// A 3D view of a recorded reach: one self-contained HTML page (three.js, offline).
    View(view::Args),
    /// Run a world (MuJoCo, or the kinematic world): babble through the servos, encoders and
    /// camera, learn the schema, reach open and closed loop; frames, schema and CSVs out.
    World(world::Args),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Robots(a) => robots::run(a),
        Command::Fk(a) => fk::run(a),
        Command::Babble(a) => babble::run(a),
        Command::Train(a) => train::run(a),
        Command::Adapt(a) => adapt::run(a),
        Command::EvalSchema(a) => eval_schema::run(a),
        Command::Reach(a) => reach::run(a),
        Command::Report(a) => report::run(a),
        Command::Demo(a) => demo::run(a),
        Command::View(a) => view::run(a),
        Command::Task(a) => task::run(a),
        Command::World(a) => world::run(a),
        #[cfg(feature = "service")]
        Command::Serve(a) => serve::run(a),
        #[cfg(feature = "ros2")]
        Command::Ros2(a) => ros2::run_node(a),
        #[cfg(feature = "service")]
        Command::BenchService(a) => serve::bench(a),
        #[cfg(feature = "service")]
        Command::Router(a) => router::run(a),
        #[cfg(not(feature = "service"))]
        Command::Serve(_) => unbuilt("serve", "the service", "service"),
        #[cfg(not(feature = "service"))]
        Command::Router(_) => unbuilt("router", "the fleet's router", "service"),
        #[cfg(not(feature = "service"))]
        Command::BenchService(_) => unbuilt("bench-service", "the service", "service"),
        #[cfg(not(feature = "ros2"))]
        Command::Ros2(_) => unbuilt("ros2", "the ROS 2 node", "ros2"),
    }
}

/// A command this build left out. Its arguments are taken as they come, so that it says how to
/// build it instead of failing as an unknown command.
#[cfg(not(all(feature = "service", feature = "ros2")))]
#[derive(clap::Args, Debug)]
pub struct Unbuilt {
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    _args: Vec<String>,
}

#[cfg(not(all(feature = "service", feature = "ros2")))]
fn unbuilt(command: &str, what: &str, feature: &str) -> anyhow::Result<()> {
    anyhow::bail!(
        "bodyschema {command}: built without {what}; build it with the `{feature}` feature: \
         cargo install --path . --features {feature} (or cargo run --release --features {feature} \
         -- {command} ...)"
    )
}

/// The command line, recorded in the files we write (the program as `bodyschema`, wherever the
/// binary lives).
pub fn command_line() -> String {
    std::iter::once("bodyschema".to_string())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ")
}
