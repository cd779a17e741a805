//! The monitor's pure core (STYLE habit 1): [`tick`] turns one GNSS fix and
//! the latest telemetry into a decision (Φ → actor → setpoint → critic q →
//! detectors → latch → response), [`response`] is the response policy's
//! state machine. No I/O, no clock reads: the daemon, `replay` and `eval`
//! are the shells around it.

pub mod response;
pub mod tick;

pub use response::{Policy, PolicyError, Response, ResponseAction, ResponseState, Step};
pub use tick::{
    Decision, DetectorReport, DetectorSlot, EstimatorInput, FixInput, InputConverter, Mode,
    Monitor, NavSource, ObservedTelemetry, ObstacleInput, ReceiverDiagnostics, SHIPPED_PRIMARY,
    Signal, TickConfig, TickError, TickInputs, TickStatus, detector_index, paper_bocpd,
    shipped_bocpd_dq, standard_detectors, telemetry_from_observation,
};
