//! The monitor's pure core (STYLE habit 1): [`tick`] turns one GNSS fix and
//! the latest telemetry into a decision (Φ → actor → setpoint → critic q →
//! detectors → latch → response), [`response`] is the response policy's
//! state machine. No I/O, no clock reads: the daemon, `replay` and `eval`
//! are the shells around it.
//!
//! The shell around it for a live link and for replay:
//! - [`daemon`]: the synchronous core (decoder, watchdog, command protocol, decision
//!   log, the tick behind the [`daemon::Brain`] seam) and its tokio shell.
//! - [`watchdog`]: heartbeat timeout → link lost / recovered.
//! - [`decision_log`]: the JSON-lines decision log.

pub mod daemon;
pub mod decision_log;
pub mod response;
pub mod tick;
pub mod watchdog;

pub use response::{Policy, PolicyError, Response, ResponseAction, ResponseState, Step};
pub use tick::{
    Decision, DetectorReport, DetectorSlot, EstimatorInput, FixInput, InputConverter, Mode,
    Monitor, NavSource, ObservedTelemetry, ObstacleInput, ReceiverDiagnostics, SHIPPED_PRIMARY,
    Signal, TickConfig, TickError, TickInputs, TickStatus, detector_index, paper_bocpd,
    shipped_bocpd_dq, standard_detectors, telemetry_from_observation,
};
