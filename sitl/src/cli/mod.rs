//! The `driftguard-sitl` command line: one module per subcommand. This
//! directory and `main.rs` are the edge: the only places `anyhow` is used.

use clap::{Parser, Subcommand};

pub mod gnss_solve;
pub mod run;
pub mod serve;

/// driftguard-sitl: the simulated world driftguard rehearses against.
#[derive(Debug, Parser)]
#[command(name = "driftguard-sitl", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Fly a scenario headless with fixed flow-field parameters; write a CSV.
    Run(run::RunArgs),
    /// Position a real receiver from RINEX 2 observation + navigation files.
    GnssSolve(gnss_solve::GnssSolveArgs),
    /// Serve the world over MAVLink as an ArduCopter-like autopilot.
    Serve(serve::ServeArgs),
}

/// Dispatch a parsed command line.
///
/// # Errors
/// Whatever the subcommand reports, as one line for the user.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run(a) => run::run(a),
        Command::GnssSolve(a) => gnss_solve::run(a),
        Command::Serve(a) => serve::run(a),
    }
}
