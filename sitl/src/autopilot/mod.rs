//! The SITL autopilot: [`World`](crate::world::World) behind an
//! ArduCopter-like MAVLink endpoint (system 1, component 1) — what
//! `driftguard-sitl serve` runs and what `driftguard rehearse` talks to — or,
//! with `--autopilot px4` ([`AutopilotKind::Px4`]), a PX4-like one over the same
//! dynamics (see [`core::px4`]).
//!
//! - [`core`]: the pure state machine (modes, commands, setpoints, streams,
//!   outcome), one world tick per [`core::Autopilot::step`].
//! - [`messages`]: MAVLink messages built from an observation (ENU → WGS84).
//! - `transport`: UDP on a socket we own (one datagram parsed at a time),
//!   TCP and serial through the mavlink crate.
//! - [`shell`]: the tokio loop — the connection, the clocks (real time,
//!   speed-up, lockstep), HEARTBEAT at 1 Hz, shutdown. Entry point [`serve`].
//!
//! The MAVLink pitfalls handled here: MAVLink 1 peers are heard (our UDP
//! parser takes both versions; the crate's TCP/serial connections get
//! `set_allow_recv_any_version(true)`; we send MAVLink 2); a CRC-valid frame
//! whose payload does not parse (e.g. an unknown enum value,
//! `ParserError::InvalidEnum`) is counted and skipped, never fatal; a `udpin`
//! endpoint that has not heard its peer yet sends nothing (`Ok(0)`): counted
//! as unsent, not as sent; junk in one UDP datagram never swallows the next; every frame carries the explicit
//! header 1/1 (never the crate's default 255/0).
//!
//! Clocks (see [`Clock`]): real time advances one tick per dt of wall time
//! (so MAVProxy can fly it); `Clock::Realtime { speedup }` divides that
//! period; [`Clock::Lockstep`] advances one tick per tick message from the
//! companion (by default its SET_POSITION_TARGET_LOCAL_NED) or after a
//! timeout (counted), so that a rehearsal is deterministic for a seed.

pub mod core;
pub mod ending;
pub mod messages;
pub mod shell;
mod transport;

pub use self::core::{Autopilot, AutopilotKind, Counters, EpisodeReport, Mode};
pub use self::ending::{Ending, position_source};
pub use self::shell::{
    Clock, LinkSpec, ServeConfig, ServeError, ServeSummary, TickMessage, load_signing_key,
    parse_signing_key, serve,
};
