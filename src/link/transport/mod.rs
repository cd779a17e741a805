//! A thin tokio wrapper over the mavlink crate's connections — the only code here that
//! knows about sockets (own the socket, bound every wait).
//!
//! - UDP (`udpin:` / `udpout:`) runs on a socket we own and parses each datagram on its
//!   own (`src/link/udp.rs`): junk in one datagram, even a stray frame start at its end,
//!   never eats frames of the next; skipped bytes are counted ([`Link::skipped_bytes`]).
//!   TCP and serial are byte streams and stay on the crate's connections.
//!
//! - Connection strings as the crate knows them: `udpin:HOST:PORT`, `udpout:HOST:PORT`,
//!   `tcpin:HOST:PORT`, `tcpout:HOST:PORT`, `serial:PORT:BAUD`.
//! - MAVLink 1 and 2 are both received (`set_allow_recv_any_version(true)`); we send
//!   MAVLink 2.
//! - Every receive has a timeout ([`LinkOptions::recv_timeout`]); connecting too.
//! - Frames are received raw and decoded here with the crate's parser, so an unknown
//!   enum value is a counted [`LinkError::Parse`], never a silent drop or a stop, and
//!   the raw bytes are available for `--record`.
//! - We serialise (and sign) outgoing frames ourselves with our own sequence counter
//!   and send them raw: [`Sent::frame`] is exactly what went on the wire. A send that
//!   wrote nothing (a `udpin` link that has not heard its peer yet) is
//!   [`LinkError::NothingSent`].
//! - Errors are sorted by [`LinkError::class`] into silent (a quiet link: the watchdog
//!   decides), transient (log rate-limited with [`RateLimit`], carry on) and fatal
//!   (reconnect or stop).
//! - Optional MAVLink 2 signing ([`SigningKey`]): outgoing frames are signed, incoming
//!   unsigned or wrongly signed frames are dropped by the crate's reader. Signing
//!   timestamps survive a restart ([`SigningTimestamps`], kept in the monitor's state
//!   file): [`Link::restore_signing`] makes a restarted link sign above every
//!   timestamp used before and drop a signed frame at or below its stream's saved
//!   timestamp (a replay captured before the restart). The crate's own timestamps
//!   cannot be read or seeded, so we sign with our own clock and check the floors
//!   after the crate's signature check.
//!
//! # Signing key files
//! A key file holds the 32-byte secret either as exactly 64 hexadecimal characters
//! (optionally followed by a newline) or as exactly 32 raw bytes. It is refused, with
//! one line naming the file, when:
//! - its mode lets the group or others read it (`mode & 0o077 != 0`, Unix): a shared
//!   secret that other accounts can read authenticates nothing, and a warning scrolls
//!   by unseen in a service's journal, so the monitor does not start (`chmod 600`);
//! - it is text that is not 64 hex characters — in particular 32 printable characters,
//!   which would otherwise pass as "32 raw bytes": that is a passphrase, and using its
//!   characters as the key would not match MAVProxy's key for the same passphrase
//!   (random 32 raw bytes are all printable with probability (95/256)^32 ≈ 10⁻¹⁴);
//! - it is binary of any length but 32 (the line gives the length).
//!
//! MAVProxy's `signing setup
//! PASSPHRASE` and `signing key PASSPHRASE` derive the secret as SHA-256 of the ASCII
//! passphrase (`passphrase_to_key` in MAVProxy's `mavproxy_signing.py`); the same key
//! file is produced by
//!
//! ```sh
//! printf '%s' 'my passphrase' | sha256sum | cut -d' ' -f1 > driftguard.key
//! chmod 600 driftguard.key
//! ```
//!
//! # Code
//! - `error`: [`LinkError`], its sorting into [`ErrorClass`] and the [`RateLimit`] for
//!   logging the transient ones;
//! - `key`: [`SigningKey`] and the key file rules above ([`KeyError`]);
//! - `signing`: the signing timestamps, ours and per stream, and their persistence
//!   ([`SigningTimestamps`]);
//! - `link`: [`Link`], its options and what it hands back ([`Received`], [`Sent`]);
//! - `connect`: the connection strings and opening a link;
//! - `recv` and `send`: one frame in (bounded wait, decode, replay check) and one out.

use std::time::Duration;

mod connect;
mod error;
mod key;
mod link;
mod recv;
mod send;
mod signing;

#[cfg(test)]
mod tests;

pub use crate::link::udp::SigningDrops;
pub use error::{ErrorClass, LinkError, RateLimit};
pub use key::{KeyError, SigningKey};
pub use link::{Link, LinkOptions, Received, Sent};
pub(crate) use signing::Signing;
pub use signing::{SigningTimestamps, StreamTimestamp, signing_units};

/// Default bound on one receive.
pub const DEFAULT_RECV_TIMEOUT: Duration = Duration::from_millis(500);
/// Default bound on connecting (`tcpin` waits for its peer this long).
pub const DEFAULT_CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

/// Which kind of transport a link runs on (decides how errors are sorted).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TransportKind {
    /// `udpin:` / `udpout:`.
    Udp,
    /// `tcpin:` / `tcpout:`.
    Tcp,
    /// `serial:PORT:BAUD`.
    Serial,
}
