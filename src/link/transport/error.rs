//! The errors of a link and how the caller reacts to each: silent (a quiet link: the
//! watchdog decides), transient (logged rate-limited, counted, carry on) or fatal
//! (reconnect or stop).

use std::io;

use mavlink::error::ParserError;
use thiserror::Error;

use super::TransportKind;

/// How the caller should react to an error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum ErrorClass {
    /// Nothing arrived in time; not an error of the link (the watchdog decides).
    Silent,
    /// Log (rate-limited), count, carry on.
    Transient,
    /// The link is unusable: reconnect or stop.
    Fatal,
}

/// Errors of a link.
#[derive(Debug, Error)]
pub enum LinkError {
    /// The connection string is not one the crate knows.
    #[error(
        "bad connection string {address:?} (want udpin:, udpout:, tcpin:, tcpout: or serial:PORT:BAUD): {reason}"
    )]
    BadAddress {
        /// The string.
        address: String,
        /// What is wrong.
        reason: String,
    },
    /// Opening the connection failed.
    #[error("cannot open {address}: {source}")]
    Connect {
        /// The connection string.
        address: String,
        /// The I/O error.
        #[source]
        source: io::Error,
    },
    /// Opening the connection did not finish in time (`tcpin` with no peer).
    #[error("opening {address} timed out after {timeout_ms} ms")]
    ConnectTimeout {
        /// The connection string.
        address: String,
        /// The bound.
        timeout_ms: u64,
    },
    /// No frame arrived within the receive timeout.
    #[error("no MAVLink frame within {timeout_ms} ms")]
    RecvTimeout {
        /// The bound.
        timeout_ms: u64,
    },
    /// A CRC-valid frame the parser rejected (unknown enum value, bad payload).
    #[error("undecodable frame (message id {message_id}): {detail}")]
    Parse {
        /// Its message id.
        message_id: u32,
        /// It was an unknown enum value (`ParserError::InvalidEnum`).
        invalid_enum: bool,
        /// The parser's description.
        detail: String,
    },
    /// Receiving failed.
    #[error("receive failed on {kind:?} link: {source}")]
    Recv {
        /// Transport kind.
        kind: TransportKind,
        /// The I/O error.
        #[source]
        source: io::Error,
    },
    /// Sending failed.
    #[error("send failed on {kind:?} link: {source}")]
    Send {
        /// Transport kind.
        kind: TransportKind,
        /// The I/O error.
        #[source]
        source: io::Error,
    },
    /// The connection wrote nothing: a `udpin` link that has not heard its peer yet.
    #[error("nothing was sent: no peer heard yet")]
    NothingSent,
    /// The message cannot be serialised (MAVLink 1 for an id above 255).
    #[error("cannot serialise {name}")]
    Encode {
        /// Message name.
        name: &'static str,
    },
}

fn io_class(kind: TransportKind, e: &io::Error) -> ErrorClass {
    use io::ErrorKind as K;
    match e.kind() {
        K::WouldBlock | K::TimedOut | K::Interrupted => ErrorClass::Silent,
        // A UDP socket does not "close": ICMP unreachable (peer not up yet), an empty
        // datagram (read as EOF by the reader) and the like are passing.
        _ if kind == TransportKind::Udp => ErrorClass::Transient,
        K::UnexpectedEof
        | K::ConnectionReset
        | K::ConnectionAborted
        | K::BrokenPipe
        | K::NotConnected => ErrorClass::Fatal,
        _ => ErrorClass::Transient,
    }
}

impl LinkError {
    /// Silent, transient or fatal (see the module doc).
    #[must_use]
    pub fn class(&self) -> ErrorClass {
        match self {
            Self::RecvTimeout { .. } => ErrorClass::Silent,
            Self::Parse { .. } | Self::NothingSent => ErrorClass::Transient,
            Self::Recv { kind, source } | Self::Send { kind, source } => io_class(*kind, source),
            Self::BadAddress { .. }
            | Self::Connect { .. }
            | Self::ConnectTimeout { .. }
            | Self::Encode { .. } => ErrorClass::Fatal,
        }
    }
}

/// A frame the parser rejected, as a [`LinkError::Parse`] (transient).
pub(super) fn parse_error(message_id: u32, p: &ParserError) -> LinkError {
    LinkError::Parse {
        message_id,
        invalid_enum: matches!(p, ParserError::InvalidEnum { .. }),
        detail: p.to_string(),
    }
}

/// Rate limit for logging transient errors (time is an argument): at most one line
/// per `interval_us`, reporting how many were suppressed in between.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RateLimit {
    interval_us: u64,
    last_us: Option<u64>,
    suppressed: u64,
}

impl RateLimit {
    /// At most one admitted event per `interval_us`.
    #[must_use]
    pub fn new(interval_us: u64) -> Self {
        Self {
            interval_us,
            last_us: None,
            suppressed: 0,
        }
    }

    /// Whether to log an event at `now_us`: `Some(n)` with the number suppressed since
    /// the last admitted one, or `None` (counted as suppressed).
    pub fn admit(&mut self, now_us: u64) -> Option<u64> {
        match self.last_us {
            Some(last) if now_us.saturating_sub(last) < self.interval_us => {
                self.suppressed += 1;
                None
            }
            _ => {
                self.last_us = Some(now_us);
                Some(std::mem::take(&mut self.suppressed))
            }
        }
    }
}
