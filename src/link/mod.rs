//! The MAVLink link layer: the only code in driftguard that touches `mavlink` types.
//!
//! - [`telemetry`]: the ONE conversion from received MAVLink messages to typed,
//!   validated telemetry in SI units (degrees, metres, m/s) that the monitor's tick
//!   consumes; rejects NaN/out-of-range fields, filters other system ids, detects time
//!   going backwards. Live links, tlog replay and tests all go through it.
//! - [`encode`]: builders for what the companion sends, always with an explicit header
//!   (our system id = the vehicle's, component 191).
//! - [`command`]: the MAVLink command protocol (COMMAND_LONG → COMMAND_ACK, resend with
//!   `confirmation` incremented, bounded retries) as a pure state machine; time is an
//!   argument.
//! - [`tlog`]: reader and writer of `.tlog` files (8-byte big-endian µs timestamp + raw
//!   frame); bad frames are counted and skipped, never fatal.
//! - [`replay`]: the replay loop over a tlog, feeding telemetry to a swappable sink
//!   (the tick, later).
//! - [`watchdog`]: link liveness from the autopilot's heartbeat (connected / lost /
//!   recovered), pure, time as an argument.
//! - [`transport`]: a thin tokio wrapper over the crate's connections (`udpin:`,
//!   `udpout:`, `tcpin:`, `tcpout:`, `serial:PORT:BAUD`) with a bounded wait on every
//!   receive, errors sorted silent/transient/fatal, and optional MAVLink 2 signing.
//!
//! The message set is the crate's `all` dialect: it holds ArduPilot's
//! SET_EKF_SOURCE_SET and development's GNSS_INTEGRITY in one type.

pub mod command;
pub mod encode;
pub mod replay;
pub mod telemetry;
pub mod tlog;
pub mod transport;
pub(crate) mod udp;
pub mod watchdog;

/// The MAVLink message set used on every link (the crate's `all` dialect).
pub use mavlink::dialects::all as dialect;

/// One MAVLink message of the [`dialect`].
pub type MavMessage = mavlink::dialects::all::MavMessage;

/// The header of a MAVLink frame (sequence, system id, component id).
pub use mavlink::MavHeader;

/// MAVLink protocol version of a frame.
pub use mavlink::MavlinkVersion;
