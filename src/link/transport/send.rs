//! Sending: we serialise (and sign) each frame ourselves with our own sequence counter
//! and write it raw, so [`Sent::frame`] is exactly what went on the wire; a send that
//! wrote nothing is an error.

use std::sync::atomic::Ordering;

use mavlink::error::MessageWriteError;
use mavlink::{AsyncMavConnection, MAVLinkMessageRaw, MAVLinkV2MessageRaw, Message};

use super::link::Conn;
use super::{Link, LinkError, Sent};
use crate::link::{MavHeader, MavMessage};

impl Link {
    /// Send `message` with our identity's header (MAVLink 2, signed if configured).
    ///
    /// # Errors
    /// [`LinkError::NothingSent`] when no peer is known yet (`udpin`),
    /// [`LinkError::Send`] on I/O errors.
    pub async fn send(&self, message: &MavMessage) -> Result<Sent, LinkError> {
        let header = self.options.identity.header(0);
        self.send_as(header, message).await
    }

    /// Send `message` with `header`'s system and component ids (the SITL speaks as
    /// the autopilot); the sequence is this link's own counter.
    ///
    /// # Errors
    /// As [`Link::send`].
    pub async fn send_as(
        &self,
        header: MavHeader,
        message: &MavMessage,
    ) -> Result<Sent, LinkError> {
        let header = MavHeader {
            sequence: self.sequence.fetch_add(1, Ordering::Relaxed),
            ..header
        };
        let mut raw = MAVLinkV2MessageRaw::new();
        match &self.signing {
            Some(signing) => {
                raw.serialize_message_for_signing(header, message);
                signing.sign(&mut raw);
            }
            None => raw.serialize_message(header, message),
        }
        let frame = raw.raw_bytes().to_vec();
        let bytes = self.send_frame(MAVLinkMessageRaw::V2(raw)).await?;
        Ok(Sent { bytes, frame })
    }

    /// Send a MAVLink 1 frame (for tests and old peers; never signed).
    ///
    /// # Errors
    /// [`LinkError::Encode`] for an id above 255, else as [`Link::send`].
    pub async fn send_v1_as(
        &self,
        header: MavHeader,
        message: &MavMessage,
    ) -> Result<Sent, LinkError> {
        if message.message_id() > 255 {
            return Err(LinkError::Encode {
                name: message.message_name(),
            });
        }
        let header = MavHeader {
            sequence: self.sequence.fetch_add(1, Ordering::Relaxed),
            ..header
        };
        let mut raw = mavlink::MAVLinkV1MessageRaw::new();
        raw.serialize_message(header, message);
        let frame = raw.raw_bytes().to_vec();
        let bytes = self.send_frame(MAVLinkMessageRaw::V1(raw)).await?;
        Ok(Sent { bytes, frame })
    }

    /// Write one serialised frame; a write of nothing is [`LinkError::NothingSent`].
    async fn send_frame(&self, raw: MAVLinkMessageRaw) -> Result<usize, LinkError> {
        let sent = match &self.conn {
            Conn::Udp(u) => {
                let frame = match &raw {
                    MAVLinkMessageRaw::V1(r) => r.raw_bytes(),
                    MAVLinkMessageRaw::V2(r) => r.raw_bytes(),
                };
                u.send(frame).await.map_err(MessageWriteError::Io)
            }
            Conn::Stream(c) => c.send_raw(&raw).await,
        };
        match sent {
            Ok(0) => Err(LinkError::NothingSent),
            Ok(n) => Ok(n),
            Err(MessageWriteError::Io(source)) => Err(LinkError::Send {
                kind: self.kind,
                source,
            }),
            Err(_) => Err(LinkError::Encode { name: "frame" }),
        }
    }
}
