//! The command line: one module per subcommand, each with its clap `Args` and
//! its `run`. This directory and `main.rs` are the edge of the program: the
//! only places `anyhow` is used; everything below returns typed errors.

use clap::{Parser, Subcommand};

pub mod calibrate;
pub mod calibrate_logs;
pub mod detect;
pub mod eval;
pub mod fly;
pub mod monitor;
pub mod rehearse;
pub mod replay;
pub mod replay_log;
pub mod train;

/// driftguard: catch drift-evasive GNSS spoofing from an RL critic's values.
#[derive(Debug, Parser)]
#[command(name = "driftguard", version, about)]
pub struct Cli {
    /// Log filter for people-facing logs (tracing `EnvFilter` syntax).
    #[arg(long, global = true, default_value = "info")]
    pub log: String,
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a change detector over a CSV column.
    Detect(detect::DetectArgs),
    /// Train the DDPG agent on nominal flights.
    Train(train::TrainArgs),
    /// Fly headless episodes with the agent and print a JSON summary.
    Fly(fly::FlyArgs),
    /// Calibrate the per-model detector parameters on calibration seeds (writes model.json's `detectors` table).
    Calibrate(calibrate::CalibrateArgs),
    /// Reproduce the paper's experiment and the sweeps beyond it.
    Eval(eval::EvalArgs),
    /// Run the companion monitor against a MAVLink autopilot.
    Monitor(monitor::MonitorArgs),
    /// Run the monitor's tick over a recorded tlog.
    Replay(replay::ReplayArgs),
    /// Rehearse attacks end to end against the bundled SITL.
    Rehearse(rehearse::RehearseArgs),
}

/// Dispatch a parsed command line.
///
/// # Errors
/// Whatever the subcommand reports, as one line for the user.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Detect(a) => detect::run(a),
        Command::Train(a) => train::run(a),
        Command::Fly(a) => fly::run(a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Monitor(a) => monitor::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Rehearse(a) => rehearse::run(a),
    }
}
