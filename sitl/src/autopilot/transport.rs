//! The SITL's side of the wire: UDP on a socket we own, TCP and serial
//! through the mavlink crate's connections.
//!
//! Why UDP is ours: the crate's UDP connection feeds every datagram into one
//! byte stream, so junk that looks like the start of a long frame (a stray
//! 0xFE / 0xFD) swallows the datagrams after it until enough bytes arrived.
//! Here each datagram is parsed on its own (frames never span datagrams on
//! UDP): whatever a datagram holds cannot affect the next one.
//!
//! Both paths: MAVLink 1 and 2 are received, MAVLink 2 is sent, every frame
//! carries the header the caller gives (system 1 / component 1), a CRC-valid
//! frame whose payload does not parse (unknown enum value) is reported as a
//! counted [`Incoming::ParseError`], and a `udpin` endpoint that has heard no
//! peer yet sends nothing and says so (`Ok(0)`). With a signing key, frames
//! we send are signed and only correctly signed MAVLink 2 frames are
//! accepted.

use super::messages::MavMessage;
use super::shell::{LinkSpec, ServeError};
use mavlink::error::{MessageReadError, ParserError};
use mavlink::{
    AsyncConnectable, AsyncMavConnection, ConnectionAddress, MAVLinkMessageRaw,
    MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, SigningConfig, SigningData,
};
use std::io;
use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use tokio::sync::mpsc;

type Connection = mavlink::AsyncConnection<MavMessage>;

/// Largest UDP datagram we read.
const DATAGRAM_MAX: usize = 65_536;

/// What the receive task hands over.
pub(crate) enum Incoming {
    /// A frame that parsed.
    Frame(MavHeader, Box<MavMessage>),
    /// A CRC-valid frame whose payload did not parse.
    ParseError { invalid_enum: bool },
    /// The stream transport failed (TCP closed, serial error).
    Failed(io::Error),
}

/// Our own UDP endpoint.
pub(crate) struct UdpLink {
    socket: tokio::net::UdpSocket,
    /// Where we send: fixed for udpout, the last sender for udpin.
    peer: Mutex<Option<SocketAddr>>,
    inbound: bool,
    signing: Option<SigningData>,
    sequence: AtomicU8,
}

/// An open link.
pub(crate) enum Transport {
    Udp(Arc<UdpLink>),
    Stream(Arc<Connection>),
}

fn bad(address: &str, reason: impl Into<String>) -> ServeError {
    ServeError::BadAddress {
        address: address.to_owned(),
        reason: reason.into(),
    }
}

fn resolve(address: &str, host_port: &str) -> Result<SocketAddr, ServeError> {
    host_port
        .to_socket_addrs()
        .map_err(|e| bad(address, e.to_string()))?
        .next()
        .ok_or_else(|| bad(address, "resolves to no address"))
}

fn signing(key: Option<[u8; 32]>) -> Option<SigningConfig> {
    // Sign what we send; accept only correctly signed frames.
    key.map(|k| SigningConfig::new(k, 0, true, false))
}

impl Transport {
    /// Open `link`.
    pub(crate) async fn open(
        link: LinkSpec,
        key: Option<[u8; 32]>,
    ) -> Result<Transport, ServeError> {
        let connect_err = |address: &str| {
            let address = address.to_owned();
            move |source| ServeError::Connect { address, source }
        };
        let (socket, peer, inbound, label) = match link {
            LinkSpec::Address(a) => {
                let Some((scheme, rest)) = a.split_once(':') else {
                    return Err(bad(&a, "no scheme"));
                };
                match scheme {
                    "udpin" => {
                        let local = resolve(&a, rest)?;
                        let s = tokio::net::UdpSocket::bind(local)
                            .await
                            .map_err(connect_err(&a))?;
                        (s, None, true, a)
                    }
                    "udpout" => {
                        let dest = resolve(&a, rest)?;
                        let any: SocketAddr = if dest.is_ipv4() {
                            SocketAddr::from(([0, 0, 0, 0], 0))
                        } else {
                            SocketAddr::from(([0u16; 8], 0))
                        };
                        let s = tokio::net::UdpSocket::bind(any)
                            .await
                            .map_err(connect_err(&a))?;
                        (s, Some(dest), false, a)
                    }
                    "tcpin" | "tcpout" | "serial" => {
                        return Self::open_stream(&a, key).await;
                    }
                    _ => return Err(bad(&a, format!("unknown scheme {scheme:?}"))),
                }
            }
            LinkSpec::Udp { socket, inbound } => {
                let label = socket
                    .local_addr()
                    .map(|a| format!("udp socket {a}"))
                    .unwrap_or_else(|_| "udp socket".to_owned());
                let peer = if inbound {
                    None
                } else {
                    Some(socket.peer_addr().map_err(connect_err(&label))?)
                };
                socket.set_nonblocking(true).map_err(connect_err(&label))?;
                let s = tokio::net::UdpSocket::from_std(socket).map_err(connect_err(&label))?;
                (s, peer, inbound, label)
            }
        };
        tracing::debug!(link = %label, "udp link open");
        Ok(Transport::Udp(Arc::new(UdpLink {
            socket,
            peer: Mutex::new(peer),
            inbound,
            signing: signing(key).map(SigningData::from_config),
            sequence: AtomicU8::new(0),
        })))
    }

    async fn open_stream(address: &str, key: Option<[u8; 32]>) -> Result<Transport, ServeError> {
        let parsed =
            ConnectionAddress::parse_address(address).map_err(|e| bad(address, e.to_string()))?;
        let mut conn = parsed
            .connect_async::<MavMessage>()
            .await
            .map_err(|source| ServeError::Connect {
                address: address.to_owned(),
                source,
            })?;
        conn.set_protocol_version(MavlinkVersion::V2);
        conn.set_allow_recv_any_version(true);
        conn.setup_signing(signing(key));
        Ok(Transport::Stream(Arc::new(conn)))
    }

    /// Send `msg` with `header`'s ids (our own sequence numbers). `Ok(0)`:
    /// no peer known yet, nothing sent.
    pub(crate) async fn send(&self, header: &MavHeader, msg: &MavMessage) -> io::Result<usize> {
        match self {
            Transport::Stream(c) => c.send(header, msg).await.map_err(|e| match e {
                mavlink::error::MessageWriteError::Io(e) => e,
                other => io::Error::other(other.to_string()),
            }),
            Transport::Udp(u) => {
                let Some(peer) = *u.peer.lock().map_err(|_| io::Error::other("peer lock"))? else {
                    return Ok(0);
                };
                let header = MavHeader {
                    sequence: u.sequence.fetch_add(1, Ordering::Relaxed),
                    ..*header
                };
                let mut raw = MAVLinkV2MessageRaw::new();
                match &u.signing {
                    Some(s) => {
                        raw.serialize_message_for_signing(header, msg);
                        s.sign_message(&mut raw);
                    }
                    None => raw.serialize_message(header, msg),
                }
                u.socket.send_to(raw.raw_bytes(), peer).await
            }
        }
    }

    /// Start the receive task feeding `tx`; it ends when `tx` is closed or
    /// (stream transports) the link fails.
    pub(crate) fn spawn_receiver(&self, tx: mpsc::Sender<Incoming>) -> tokio::task::JoinHandle<()> {
        match self {
            Transport::Udp(u) => tokio::spawn(receive_udp(Arc::clone(u), tx)),
            Transport::Stream(c) => tokio::spawn(receive_stream(Arc::clone(c), tx)),
        }
    }
}

fn parse_raw(raw: &MAVLinkMessageRaw) -> Incoming {
    let header = MavHeader {
        system_id: raw.system_id(),
        component_id: raw.component_id(),
        sequence: raw.sequence(),
    };
    match MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
        Ok(msg) => Incoming::Frame(header, Box::new(msg)),
        Err(e) => Incoming::ParseError {
            invalid_enum: matches!(e, ParserError::InvalidEnum { .. }),
        },
    }
}

/// The frames of one datagram (frames never span datagrams on UDP).
fn datagram_frames(bytes: &[u8], signing: Option<&SigningData>, out: &mut Vec<Incoming>) {
    let mut reader = mavlink::MavlinkReader::new(bytes);
    loop {
        match reader.read_any_raw_message_signed::<MavMessage>(signing) {
            Ok(raw) => out.push(parse_raw(&raw)),
            Err(MessageReadError::Parse(e)) => out.push(Incoming::ParseError {
                invalid_enum: matches!(e, ParserError::InvalidEnum { .. }),
            }),
            // End of the datagram (a truncated frame at its end is dropped).
            Err(MessageReadError::Io(_)) => return,
        }
    }
}

async fn receive_udp(u: Arc<UdpLink>, tx: mpsc::Sender<Incoming>) {
    let mut buf = vec![0u8; DATAGRAM_MAX];
    let mut items = Vec::new();
    loop {
        let (n, from) = match u.socket.recv_from(&mut buf).await {
            Ok(x) => x,
            Err(e) => {
                // ICMP "port unreachable" of an earlier send and the like:
                // UDP never closes, carry on.
                tracing::debug!("udp receive error: {e}");
                continue;
            }
        };
        items.clear();
        datagram_frames(&buf[..n], u.signing.as_ref(), &mut items);
        if u.inbound && items.iter().any(|i| matches!(i, Incoming::Frame(..))) {
            // Answer whoever spoke last (only a real MAVLink peer counts).
            if let Ok(mut p) = u.peer.lock() {
                *p = Some(from);
            }
        }
        for item in items.drain(..) {
            if tx.send(item).await.is_err() {
                return;
            }
        }
    }
}

async fn receive_stream(conn: Arc<Connection>, tx: mpsc::Sender<Incoming>) {
    loop {
        let item = match conn.recv_raw().await {
            Ok(raw) => parse_raw(&raw),
            Err(MessageReadError::Parse(e)) => Incoming::ParseError {
                invalid_enum: matches!(e, ParserError::InvalidEnum { .. }),
            },
            Err(MessageReadError::Io(e)) => {
                let _ = tx.send(Incoming::Failed(e)).await;
                return;
            }
        };
        if tx.send(item).await.is_err() {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::all as dialect;

    fn frame(version: MavlinkVersion, mode: u32) -> Vec<u8> {
        let hb = MavMessage::HEARTBEAT(dialect::HEARTBEAT_DATA {
            custom_mode: mode,
            mavtype: dialect::MavType::MAV_TYPE_GCS,
            autopilot: dialect::MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: dialect::MavModeFlag::empty(),
            system_status: dialect::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        let h = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        let mut v = Vec::new();
        mavlink::write_versioned_msg(&mut v, version, h, &hb).unwrap();
        v
    }

    fn modes(items: &[Incoming]) -> Vec<u32> {
        items
            .iter()
            .filter_map(|i| match i {
                Incoming::Frame(_, m) => match m.as_ref() {
                    MavMessage::HEARTBEAT(h) => Some(h.custom_mode),
                    _ => None,
                },
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_datagram_ending_in_a_partial_frame_does_not_touch_the_next() {
        let mut out = Vec::new();
        // A stray MAVLink 2 magic + huge length at the end of one datagram…
        let mut first = frame(MavlinkVersion::V2, 1);
        first.extend_from_slice(b"junk\xfd\xff\x00");
        datagram_frames(&first, None, &mut out);
        // …and a MAVLink 1 frame alone in the next.
        datagram_frames(&frame(MavlinkVersion::V1, 2), None, &mut out);
        assert_eq!(modes(&out), [1, 2]);
    }

    #[test]
    fn signed_reception_drops_unsigned_frames() {
        let key = SigningData::from_config(SigningConfig::new([3; 32], 0, true, false));
        let mut out = Vec::new();
        datagram_frames(&frame(MavlinkVersion::V2, 1), Some(&key), &mut out);
        datagram_frames(&frame(MavlinkVersion::V1, 2), Some(&key), &mut out);
        assert!(modes(&out).is_empty());
        let mut raw = MAVLinkV2MessageRaw::new();
        let h = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        let hb = MavMessage::HEARTBEAT(dialect::HEARTBEAT_DATA {
            custom_mode: 7,
            mavtype: dialect::MavType::MAV_TYPE_GCS,
            autopilot: dialect::MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: dialect::MavModeFlag::empty(),
            system_status: dialect::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        raw.serialize_message_for_signing(h, &hb);
        key.sign_message(&mut raw);
        datagram_frames(raw.raw_bytes(), Some(&key), &mut out);
        assert_eq!(modes(&out), [7]);
    }
}
