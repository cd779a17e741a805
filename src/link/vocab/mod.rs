//! The link's vocabulary: the mavlink-free types that the tick, the response policy,
//! the daemon and the evaluation speak — validated telemetry records in SI units,
//! the commands the companion sends, ArduCopter modes, STATUSTEXT severities,
//! GNSS_INTEGRITY's spoofing state and a command's outcome.
//!
//! Nothing here imports `mavlink`: the codec ([`super::telemetry`] decodes into these
//! types, [`super::encode`] encodes from them, [`super::command`] runs the command
//! protocol over them, [`super::tlog`] records frames) and the I/O
//! ([`super::transport`]) import this module, never the reverse. The numbers that
//! name MAVLink things (MAV_CMD ids, message ids, component ids) are plain integers
//! here; `encode`'s tests check them against the generated dialect.
//!
//! In three parts: [`telemetry`] (what the autopilot sends, validated, in SI units),
//! [`commands`] (identities, the commands the companion sends, modes, severities,
//! the spoofing state and a command's outcome), [`extnav`] (the companion's
//! estimate as the autopilot's frames want it, and the geodesy it needs) and [`px4`]
//! (PX4's custom modes and parameter encoding). Every item
//! is re-exported here: `link::vocab::X` is the one path.

pub mod commands;
pub mod extnav;
pub mod px4;
pub mod telemetry;

pub use commands::*;
pub use extnav::*;
pub use px4::*;
pub use telemetry::*;
