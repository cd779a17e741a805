//! The MAVLink link layer, in three parts with one-way imports:
//!
//! - the **vocabulary** [`vocab`]: the mavlink-free types the tick, the response
//!   policy, the daemon and the evaluation speak (telemetry records in SI units,
//!   [`vocab::Command`], [`vocab::CopterMode`], [`vocab::Severity`],
//!   [`vocab::SpoofingState`], [`vocab::Outcome`]). It imports nothing of MAVLink.
//! - the **codec**, which imports the vocabulary: [`telemetry`] (the ONE conversion
//!   from received MAVLink messages to validated telemetry; rejects NaN/out-of-range
//!   fields, filters other system ids, detects time going backwards; live links, tlog
//!   replay and tests all go through it), [`encode`] (builders for what the companion
//!   sends, always with an explicit header: our system id = the vehicle's, component
//!   191), [`command`] (the MAVLink command protocol as a pure state machine, time as
//!   an argument), [`tlog`] (`.tlog` reader and writer; bad frames counted and
//!   skipped), [`replay`] (the one replay loop over a tlog, into a [`replay::RecordSink`]),
//!   [`frame`] (the seams [`frame::Inbound`] and [`frame::Outbox`], so that code
//!   above the link never names a MAVLink type) and [`peer`] (a synthetic
//!   autopilot's frames, for benches and tests) and [`export`] (vocabulary records
//!   written as the tlog an autopilot's stream would make: a flight log's export).
//! - the **I/O**: [`transport`], a thin tokio wrapper over the crate's connections
//!   (`udpin:`, `udpout:`, `tcpin:`, `tcpout:`, `serial:PORT:BAUD`) with a bounded
//!   wait on every receive, errors sorted silent/transient/fatal, and optional
//!   MAVLink 2 signing; each UDP datagram is parsed on its own.
//!
//! The codec and the I/O are the only code in driftguard that names a `mavlink` type
//! (checked by `scripts/ci/10-layering.sh`). The message set is the crate's `all`
//! dialect: it holds ArduPilot's SET_EKF_SOURCE_SET and development's GNSS_INTEGRITY
//! in one type.

pub mod command;
pub mod encode;
pub mod export;
pub mod frame;
pub mod peer;
pub mod replay;
pub mod telemetry;
pub mod tlog;
pub mod transport;
pub(crate) mod udp;
pub mod vocab;

/// The MAVLink message set used on every link (the crate's `all` dialect).
pub use mavlink::dialects::all as dialect;

/// One MAVLink message of the [`dialect`].
pub type MavMessage = mavlink::dialects::all::MavMessage;

/// The header of a MAVLink frame (sequence, system id, component id).
pub use mavlink::MavHeader;

/// MAVLink protocol version of a frame.
pub use mavlink::MavlinkVersion;
