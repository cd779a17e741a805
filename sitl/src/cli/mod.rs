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

/// An error as the one line a user reads: the message and its causes joined by ": ",
/// leaving out a cause whose text the line already holds (an error that prints its
/// source, as `"cannot open x: No such file (os error 2)"` does, would otherwise say
/// the OS error twice). Used by both binaries.
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        if !line.contains(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
    }
    line
}

/// Ctrl-C or SIGTERM (systemd stops a service with SIGTERM): the shutdown both
/// servers (`driftguard-sitl serve`, `driftguard monitor`) wait for. It logs nothing:
/// each caller says "shutdown requested" itself, so that the line carries the
/// caller's own name (its module path) and not this crate's.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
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

#[cfg(test)]
mod tests {
    use super::error_line;

    #[test]
    fn a_cause_already_in_the_line_is_said_once() {
        let io = std::io::Error::from(std::io::ErrorKind::NotFound);
        let io_text = io.to_string();
        let e = anyhow::Error::new(io).context(format!("cannot open x: {io_text}"));
        assert_eq!(error_line(&e), format!("cannot open x: {io_text}"));
        let e = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_line(&e), "outer: inner");
    }
}
