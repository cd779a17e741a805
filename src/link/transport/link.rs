//! The link itself: what it runs on, its options, what a receive and a send hand
//! back, and its accessors (identity, skipped bytes, the signing timestamps).

use std::fmt;
use std::sync::atomic::AtomicU8;
use std::time::Duration;

use super::signing::{Signing, SigningTimestamps};
use super::{DEFAULT_CONNECT_TIMEOUT, DEFAULT_RECV_TIMEOUT, SigningKey, TransportKind};
use crate::link::udp::UdpConn;
use crate::link::vocab::Identity;
use crate::link::{MavHeader, MavMessage, MavlinkVersion};

/// Options of a link.
#[derive(Debug, Clone)]
pub struct LinkOptions {
    /// The header of everything we send.
    pub identity: Identity,
    /// Bound on one receive.
    pub recv_timeout: Duration,
    /// Bound on opening the connection.
    pub connect_timeout: Duration,
    /// MAVLink 2 signing, if a key is given.
    pub signing: Option<SigningKey>,
    /// Signing link id.
    pub signing_link_id: u8,
}

impl LinkOptions {
    /// Defaults for `identity`: 500 ms receive timeout, 10 s connect timeout, unsigned.
    #[must_use]
    pub fn new(identity: Identity) -> Self {
        Self {
            identity,
            recv_timeout: DEFAULT_RECV_TIMEOUT,
            connect_timeout: DEFAULT_CONNECT_TIMEOUT,
            signing: None,
            signing_link_id: 0,
        }
    }
}

/// One received, decoded frame.
#[derive(Debug, Clone)]
pub struct Received {
    /// Sender and sequence.
    pub header: MavHeader,
    /// Frame version.
    pub version: MavlinkVersion,
    /// The message.
    pub message: MavMessage,
    /// The raw frame bytes (for a tlog recording).
    pub frame: Vec<u8>,
}

/// One sent frame.
#[derive(Debug, Clone)]
pub struct Sent {
    /// Bytes written.
    pub bytes: usize,
    /// The frame exactly as written.
    pub frame: Vec<u8>,
}

/// What a link runs on: our own per-datagram UDP endpoint, or one of the crate's
/// What a link runs on: our own per-datagram UDP endpoint, or one of the crate's
/// stream connections (TCP, serial).
pub(super) enum Conn {
    Udp(UdpConn),
    Stream(mavlink::AsyncConnection<MavMessage>),
}

/// A MAVLink link: UDP on a socket we own (each datagram parsed on its own, see
/// `src/link/udp.rs`), TCP and serial over the crate's async connections (byte streams).
pub struct Link {
    /// The endpoint.
    pub(super) conn: Conn,
    /// What it runs on (decides how errors are sorted).
    pub(super) kind: TransportKind,
    /// Identity, timeouts and signing settings.
    pub(super) options: LinkOptions,
    /// Our signing state, when a key is given.
    pub(super) signing: Option<Signing>,
    /// The sequence number of our next frame.
    pub(super) sequence: AtomicU8,
    /// The connection string or label ([`Link::address`]).
    pub(super) address: String,
}

impl fmt::Debug for Link {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Link")
            .field("kind", &self.kind)
            .field("options", &self.options)
            .finish_non_exhaustive()
    }
}
impl Link {
    /// Bytes of received UDP datagrams that were not part of a delivered frame (junk,
    /// truncated frames, with signing unsigned or wrongly signed frames); always 0 on
    /// TCP and serial, whose byte streams the crate resynchronises silently.
    #[must_use]
    pub fn skipped_bytes(&self) -> u64 {
        match &self.conn {
            Conn::Udp(u) => u.skipped_bytes(),
            Conn::Stream(_) => 0,
        }
    }

    /// The signing timestamps to persist (`None` without a key). `clean_shutdown`
    /// marks the last save of a clean stop (no margin needed on restore).
    #[must_use]
    pub fn signing_timestamps(&self, clean_shutdown: bool) -> Option<SigningTimestamps> {
        self.signing.as_ref().map(|s| s.snapshot(clean_shutdown))
    }

    /// Whether the signing timestamps changed since the last
    /// [`Link::signing_timestamps`].
    #[must_use]
    pub fn signing_changed(&self) -> bool {
        self.signing.as_ref().is_some_and(|s| s.clock().dirty)
    }

    /// Restore persisted signing timestamps (before the first send or receive): we
    /// then sign above `saved.local_timestamp` and drop a signed frame of a stream at
    /// or below its saved timestamp (of a stream not saved: more than a minute below
    /// `saved.local_timestamp`). Unless the save was a clean shutdown's, `margin`
    /// (10 µs units, [`signing_units`](super::signing_units)) is added to both, covering what was used or
    /// accepted after the last periodic save. A no-op without a key.
    pub fn restore_signing(&self, saved: &SigningTimestamps, margin: u64) {
        if let Some(s) = &self.signing {
            s.restore(saved, margin);
        }
    }

    /// CRC-valid frames dropped by signing, by reason (unsigned, bad signature,
    /// replayed), on a UDP link with a key. `None` without a key, and on TCP and
    /// serial: there the mavlink crate's signed reader skips such frames without
    /// telling, so no count exists (only the replays it let through are counted, in
    /// [`Link::replays_rejected`]).
    #[must_use]
    pub fn signing_drops(&self) -> Option<super::SigningDrops> {
        match (&self.conn, &self.signing) {
            (Conn::Udp(u), Some(_)) => Some(u.signing_drops()),
            _ => None,
        }
    }

    /// What this link was opened on: the connection string (`udpin:0.0.0.0:14550`), or
    /// a label for a socket a test handed over (`udp socket 127.0.0.1:40123`).
    #[must_use]
    pub fn address(&self) -> &str {
        &self.address
    }

    /// Signed frames dropped because their timestamp was at or below the one
    /// persisted before a restart (replays).
    #[must_use]
    pub fn replays_rejected(&self) -> u64 {
        self.signing.as_ref().map_or(0, |s| s.clock().replays)
    }

    /// Transport kind.
    #[must_use]
    pub fn kind(&self) -> TransportKind {
        self.kind
    }

    /// Our identity.
    #[must_use]
    pub fn identity(&self) -> Identity {
        self.options.identity
    }
}
