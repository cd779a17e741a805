//! The companion daemon: a synchronous core driven by a thin tokio shell ("pure tick
//! in an async shell").
//!
//! - [`core`]: [`Core`], the sans-IO core (decoder, watchdog, command protocol, stream
//!   requests, decision log, and the tick behind the [`Brain`] seam), time as an
//!   argument; [`replay_into`] drives it over a recording.
//! - [`shell`]: [`run`], the tokio shell (link, timer, recording, shutdown).
//! - [`brain`]: [`TickBrain`], the real brain: model, detectors and the pure tick
//!   ([`crate::monitor`]).
//! - [`inertial`]: the IMU source choice, the IMU/attitude pairing and the time base
//!   of the samples the brain pushes to the monitor.
//! - [`readiness`]: reading the autopilot's parameters for the readiness check
//!   (`monitor --check`).
//! - [`state`]: the persisted state file (latched alarm, response state, signing
//!   timestamps) that survives a crash and a restart.
//!
//! The daemon is the only code besides the link's I/O and the CLI that knows tokio;
//! it never names a MAVLink type (frames come in as [`crate::link::frame::Inbound`],
//! go out through a [`crate::link::frame::Outbox`]).

pub mod brain;
pub mod clock;
pub mod core;
pub mod inertial;
pub mod readiness;
pub mod requests;
pub mod shell;
pub mod state;

pub use brain::{BrainConfig, BrainError, TickBrain};
pub use core::{
    Brain, BrainOutput, Core, CoreConfig, CoreStats, DaemonError, StreamIntervals, quantise_us,
    replay_into,
};
pub use shell::{
    Recorder, RunSummary, SEND_TIMEOUT, STOP_TIMEOUT, ShellClock, ShellStats, StopReason,
    TIMER_PERIOD, run,
};
