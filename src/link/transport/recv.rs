//! Receiving: one frame within the receive timeout, decoded with the crate's parser
//! (an undecodable frame is a counted [`LinkError::Parse`], never a silent drop), with
//! the raw bytes kept for a recording.

use mavlink::error::MessageReadError;
use mavlink::{AsyncMavConnection, MAVLinkMessageRaw, Message};

use super::error::parse_error;
use super::link::Conn;
use super::{Link, LinkError, Received};
use crate::link::udp::Item;
use crate::link::{MavHeader, MavMessage};

impl Link {
    /// Receive one frame, waiting at most the receive timeout.
    ///
    /// # Errors
    /// [`LinkError::RecvTimeout`] (silent), [`LinkError::Parse`] (transient; the frame
    /// is consumed, call again), [`LinkError::Recv`] (see [`LinkError::class`]).
    pub async fn recv(&self) -> Result<Received, LinkError> {
        let timeout = self.options.recv_timeout;
        let raw = tokio::time::timeout(timeout, self.recv_raw())
            .await
            .map_err(|_| LinkError::RecvTimeout {
                timeout_ms: u64::try_from(timeout.as_millis()).unwrap_or(u64::MAX),
            })??;
        let header = MavHeader {
            system_id: raw.system_id(),
            component_id: raw.component_id(),
            sequence: raw.sequence(),
        };
        let version = raw.version();
        let message_id = raw.message_id();
        let message = MavMessage::parse(version, message_id, raw.payload())
            .map_err(|p| parse_error(message_id, &p))?;
        let frame = match &raw {
            MAVLinkMessageRaw::V1(r) => r.raw_bytes().to_vec(),
            MAVLinkMessageRaw::V2(r) => r.raw_bytes().to_vec(),
        };
        Ok(Received {
            header,
            version,
            message,
            frame,
        })
    }

    /// One raw frame from the connection (UDP: the next delivered frame of a datagram;
    /// streams: the crate's reader, then the replay check). Unbounded: [`Link::recv`]
    /// bounds it.
    async fn recv_raw(&self) -> Result<MAVLinkMessageRaw, LinkError> {
        let io_err = |source| LinkError::Recv {
            kind: self.kind,
            source,
        };
        match &self.conn {
            Conn::Udp(u) => match u.recv(self.signing.as_ref()).await.map_err(io_err)? {
                Item::Frame(raw) => Ok(*raw),
                Item::Bad(p) => Err(parse_error(0, &p)),
            },
            Conn::Stream(c) => loop {
                let raw = c.recv_raw().await.map_err(|e| match e {
                    MessageReadError::Io(source) => io_err(source),
                    MessageReadError::Parse(p) => parse_error(0, &p),
                })?;
                // The crate checked the signature; a replay from before a restart
                // is dropped here (UDP does it per datagram, in `udp.rs`).
                if self.signing.as_ref().is_none_or(|s| s.admit(&raw)) {
                    return Ok(raw);
                }
            },
        }
    }
}
