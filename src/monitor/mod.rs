//! The monitor's pure core: one GNSS fix and the latest telemetry in, one decision
//! out (Φ → actor → setpoint → critic q → detectors → latch → response). No I/O, no
//! tokio, no clock reads: time is an argument. The daemon ([`crate::daemon`]),
//! `replay` and `eval` are the shells around it.
//!
//! - [`inputs`]: the tick's inputs and the one conversion from the link's telemetry.
//! - [`tick`]: the [`Monitor`] itself (the tick, the latch, the navigation source).
//! - [`decision`]: the [`Decision`] and its JSON line.
//! - [`detectors`]: the detectors the tick runs, each on its [`Signal`], and the
//!   standard set.
//! - [`ins`]: the inertial samples between two fixes and the `ins` check's status.
//! - [`profile`]: a vehicle profile (the `ins` check's noise model fitted to a
//!   vehicle's own logs).
//! - [`response`]: the response policy's state machine.
//! - [`readiness`]: the autopilot parameters each response step needs, and what
//!   the values read at connect say about them.
//! - [`watchdog`]: heartbeat timeout → link lost / recovered.
//! - [`decision_log`]: the JSON-lines decision log.
//!
//! Nothing under this folder imports tokio, the daemon, or the link's codec and
//! transports (only [`crate::link::vocab`]); `scripts/ci/10-layering.sh` checks it.

pub mod decision;
pub mod decision_log;
pub mod detectors;
pub mod inputs;
pub mod ins;
pub mod profile;
pub mod px4;
pub mod readiness;
pub mod response;
pub mod tick;
pub mod watchdog;

pub use decision::{Decision, DetectorReport, ExtNavEstimate, RollbackRecord, TickStatus};
pub use detectors::{
    DEFAULT_PRIMARY, DetectorOverrides, DetectorSlot, DetectorSpec, FALLBACK_PRIMARY, FactoryError,
    PAPER_HAZARD, PAPER_TAU, PAPER_WARMUP, Signal, build_all, detector_index, ins_config,
    monitor_specs, paper_config, primary_index, primary_note, standard_detectors,
};
pub use inputs::{
    EstimatorInput, FixInput, GroundVelocity, InputConverter, NavSource, ObstacleInput,
    ReceiverDiagnostics, TickInputs,
};
pub use ins::InsStatus;
pub use profile::{ProfileError, VehicleProfile};
pub use response::{Policy, PolicyError, Response, ResponseAction, ResponseState, Step};
pub use tick::{Mode, Monitor, TickConfig, TickError};
