//! The `bodyschema` command line: a thin edge over the library.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    // A build with debug assertions (CI's test build) checks the whole command tree, every
    // subcommand's arguments included, not only the path one invocation parses.
    #[cfg(debug_assertions)]
    <cli::Cli as clap::CommandFactory>::command().debug_assert();
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
