//! MAVLink over UDP on a socket we own, one datagram at a time.
//!
//! Why not the crate's UDP connection: it feeds every datagram into one byte stream, so
//! junk that ends in what looks like the start of a frame (a stray 0xFE / 0xFD and a
//! length) swallows the datagrams after it until enough bytes arrived — one corrupt
//! datagram can eat the next good frames. MAVLink-over-UDP peers send whole frames per
//! datagram, so here each datagram is parsed on its own:
//!
//! - a datagram holds zero or more frames; bytes that are not part of a CRC-valid (and,
//!   with signing, correctly signed) frame are skipped and counted
//!   ([`UdpConn::skipped_bytes`]);
//! - a partial frame at the end of a datagram is dropped, never carried into the next;
//! - MAVLink 1 and 2 are both accepted (without signing); with a key only correctly
//!   signed MAVLink 2 frames are (checked by the crate's own verifier,
//!   `SigningData::verify_signature`, the check its signed reader makes, but here
//!   each drop is counted by reason: [`SigningDrops`]), and of those only the ones
//!   whose signing timestamp is above the one persisted for their stream before a
//!   restart (a replay of a captured frame is dropped);
//! - `udpin` answers whoever sent the last datagram holding a valid frame (junk from a
//!   stranger does not redirect our replies); before that a send writes nothing
//!   (`Ok(0)`). A companion's `udpin` is *pinned to the vehicle*
//!   ([`UdpConn::pinned_to_vehicle`]): it answers only the address the vehicle's
//!   autopilot HEARTBEAT (its system id, component 1) last came from, so a stranger's
//!   frames — any other system, a GCS, a flood of heartbeats of another component —
//!   never receive our heartbeats, reports or commands; the address moves only on the
//!   vehicle's own heartbeat from a new address, once the old address has been quiet
//!   for 3 s (logged; with signing, only a correctly signed one counts): a stranger
//!   repeating the vehicle's heartbeat while the vehicle still beats captures nothing;
//! - once the vehicle's address is known, frames that claim the vehicle's system id
//!   from any other address are dropped and their bytes counted as skipped (a stranger
//!   impersonating the autopilot — time-0 fixes, forged acks — reaches nothing);
//! - `udpout` sends to its fixed peer.
//!
//! Receive timeouts and error sorting stay with [`super::transport::Link`].

use std::collections::VecDeque;
use std::io;
use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use mavlink::error::{MessageReadError, ParserError};
use mavlink::{MAVLinkMessageRaw, MavlinkReader};

use super::MavMessage;
use super::transport::Signing;

/// Largest UDP datagram we read (the IPv4 payload limit, rounded up).
const DATAGRAM_MAX_BYTES: usize = 65_536;

/// One item of a datagram, in wire order.
pub(crate) enum Item {
    /// A CRC-valid (and verified, when signing) raw frame.
    Frame(Box<MAVLinkMessageRaw>),
    /// The crate's reader rejected a frame.
    Bad(ParserError),
}

/// A UDP endpoint parsing each datagram on its own.
pub(crate) struct UdpConn {
    socket: tokio::net::UdpSocket,
    /// Where we send: fixed for `udpout`, the last valid sender for `udpin`.
    peer: Mutex<Option<SocketAddr>>,
    inbound: bool,
    /// `udpin` of a companion: only this system's autopilot HEARTBEAT sets `peer`
    /// ([`NOT_PINNED`]: any valid frame does; [`ANY_VEHICLE`]: the first autopilot's).
    vehicle: AtomicU32,
    /// When the vehicle's heartbeat last came from `peer` (pinned links).
    vehicle_beat: Mutex<Option<std::time::Instant>>,
    /// Frames of the last datagram not yet handed out.
    pending: Mutex<VecDeque<Item>>,
    skipped_bytes: AtomicU64,
    /// Frames signing dropped, by reason.
    signing_drops: Mutex<SigningDrops>,
}

fn raw_len(raw: &MAVLinkMessageRaw) -> usize {
    match raw {
        MAVLinkMessageRaw::V1(r) => r.raw_bytes().len(),
        MAVLinkMessageRaw::V2(r) => r.raw_bytes().len(),
    }
}

/// CRC-valid frames a signing link dropped, by why (counted on UDP only: see
/// [`super::transport::Link::signing_drops`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SigningDrops {
    /// MAVLink 1 or unsigned MAVLink 2 frames (the sender does not sign).
    pub unsigned: u64,
    /// Signed frames whose signature does not verify: another key, or a timestamp at
    /// or below the one already seen on their stream (the crate's check).
    pub bad_signature: u64,
    /// Correctly signed frames at or below the timestamp persisted before a restart
    /// (replays).
    pub replayed: u64,
}

/// Whether the crate's verifier accepts `raw` (as `read_any_raw_message_signed` does,
/// which drops without telling why): `Err` says why not.
fn verify(raw: &MAVLinkMessageRaw, signing: &Signing) -> Result<(), DropReason> {
    match raw {
        MAVLinkMessageRaw::V1(_) => Err(DropReason::Unsigned),
        MAVLinkMessageRaw::V2(r) if r.incompatibility_flags() & SIGNED_FLAG == 0 => {
            Err(DropReason::Unsigned)
        }
        MAVLinkMessageRaw::V2(r) if signing.data().verify_signature(r) => Ok(()),
        MAVLinkMessageRaw::V2(_) => Err(DropReason::BadSignature),
    }
}

#[derive(Debug, Clone, Copy)]
enum DropReason {
    Unsigned,
    BadSignature,
}

/// MAVLink 2's incompatibility flag of a signed frame.
const SIGNED_FLAG: u8 = 0x01;

/// Split one datagram into its items; returns the number of bytes that were not part of
/// a delivered frame.
#[cfg(test)]
pub(crate) fn datagram_items(
    bytes: &[u8],
    signing: Option<&Signing>,
    out: &mut VecDeque<Item>,
) -> usize {
    split_datagram(bytes, signing, out, &mut SigningDrops::default())
}

/// [`datagram_items`], counting the frames signing dropped into `drops`. The frames
/// are read unverified and verified here with the crate's own verifier, the same
/// check `read_any_raw_message_signed` makes, so that a drop can be counted by its
/// reason (the crate's signed reader skips them silently).
fn split_datagram(
    bytes: &[u8],
    signing: Option<&Signing>,
    out: &mut VecDeque<Item>,
    drops: &mut SigningDrops,
) -> usize {
    let mut reader = MavlinkReader::new(bytes);
    let mut framed = 0usize;
    loop {
        let read = reader.read_any_raw_message_signed::<MavMessage>(None);
        // Verified once: the verifier records each accepted stream timestamp.
        let verdict = match (&read, signing) {
            (Ok(raw), Some(s)) => verify(raw, s),
            _ => Ok(()),
        };
        match read {
            Ok(_) if matches!(verdict, Err(DropReason::Unsigned)) => drops.unsigned += 1,
            Ok(_) if verdict.is_err() => drops.bad_signature += 1,
            // Correctly signed but a replay of a frame from before a restart (its
            // timestamp at or below the persisted one): skipped like junk, and it
            // does not make its sender our `udpin` peer.
            Ok(raw) if signing.is_some_and(|s| !s.admit(&raw)) => drops.replayed += 1,
            Ok(raw) => {
                framed += raw_len(&raw);
                out.push_back(Item::Frame(Box::new(raw)));
            }
            Err(MessageReadError::Parse(e)) => out.push_back(Item::Bad(e)),
            // End of the datagram; a truncated frame at its end is dropped here.
            Err(MessageReadError::Io(_)) => return bytes.len().saturating_sub(framed),
        }
    }
}

/// [`UdpConn::vehicle`]: not pinned (`udpout`, or not a companion).
const NOT_PINNED: u32 = u32::MAX;
/// [`UdpConn::vehicle`]: pinned to the first autopilot heard.
const ANY_VEHICLE: u32 = u32::MAX - 1;
/// A pinned vehicle's address moves only after its old one was quiet this long (the
/// monitor's default heartbeat timeout).
const PIN_MOVE_AFTER: std::time::Duration = std::time::Duration::from_secs(3);
/// HEARTBEAT's message id.
const HEARTBEAT_ID: u32 = 0;
/// MAV_COMP_ID_AUTOPILOT1.
const AUTOPILOT_COMPONENT: u8 = super::vocab::AUTOPILOT_COMPONENT_ID;

fn lock_error() -> io::Error {
    io::Error::other("udp link state lock poisoned")
}

impl UdpConn {
    /// Bind for `udpin:HOST:PORT` (inbound) or an ephemeral local port for
    /// `udpout:HOST:PORT` (`host_port` is the part after the scheme).
    pub(crate) async fn open(inbound: bool, host_port: &str) -> io::Result<Self> {
        let addr = host_port
            .to_socket_addrs()?
            .next()
            .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "resolves to no address"))?;
        if inbound {
            let socket = tokio::net::UdpSocket::bind(addr).await?;
            Ok(Self::new(socket, None, true))
        } else {
            let any: SocketAddr = if addr.is_ipv4() {
                SocketAddr::from(([0, 0, 0, 0], 0))
            } else {
                SocketAddr::from(([0u16; 8], 0))
            };
            let socket = tokio::net::UdpSocket::bind(any).await?;
            Ok(Self::new(socket, Some(addr), false))
        }
    }

    /// Take over a bound std socket: inbound = `udpin`, else it must be connected to
    /// its peer (`udpout`).
    pub(crate) fn from_std(socket: std::net::UdpSocket, inbound: bool) -> io::Result<Self> {
        let peer = if inbound {
            None
        } else {
            Some(socket.peer_addr()?)
        };
        socket.set_nonblocking(true)?;
        let socket = tokio::net::UdpSocket::from_std(socket)?;
        Ok(Self::new(socket, peer, inbound))
    }

    fn new(socket: tokio::net::UdpSocket, peer: Option<SocketAddr>, inbound: bool) -> Self {
        Self {
            socket,
            peer: Mutex::new(peer),
            inbound,
            vehicle: AtomicU32::new(NOT_PINNED),
            vehicle_beat: Mutex::new(None),
            pending: Mutex::new(VecDeque::new()),
            skipped_bytes: AtomicU64::new(0),
            signing_drops: Mutex::new(SigningDrops::default()),
        }
    }

    /// Answer only the vehicle `system_id`: the reply address is where its autopilot's
    /// HEARTBEAT comes from (no effect on `udpout`).
    #[must_use]
    pub(crate) fn pinned_to_vehicle(self, system_id: u8) -> Self {
        // System id 0 is nobody's: the first autopilot heard is the vehicle.
        let v = if system_id == 0 {
            ANY_VEHICLE
        } else {
            u32::from(system_id)
        };
        self.vehicle.store(v, Ordering::Relaxed);
        self
    }

    /// Bytes of received datagrams that were not part of a delivered frame.
    pub(crate) fn skipped_bytes(&self) -> u64 {
        self.skipped_bytes.load(Ordering::Relaxed)
    }

    /// Frames signing dropped so far, by reason.
    pub(crate) fn signing_drops(&self) -> SigningDrops {
        match self.signing_drops.lock() {
            Ok(d) => *d,
            Err(p) => *p.into_inner(),
        }
    }

    /// The next item: queued from the last datagram, else from the next datagram that
    /// holds any. Not bounded in time (the caller bounds it); cancel-safe.
    ///
    /// # Errors
    /// The socket's I/O error (e.g. ICMP port unreachable of an earlier send).
    pub(crate) async fn recv(&self, signing: Option<&Signing>) -> io::Result<Item> {
        let mut buf = vec![0u8; DATAGRAM_MAX_BYTES];
        loop {
            if let Some(item) = self.pending.lock().map_err(|_| lock_error())?.pop_front() {
                return Ok(item);
            }
            let (n, from) = self.socket.recv_from(&mut buf).await?;
            let mut items = VecDeque::new();
            let skipped = {
                let mut drops = self.signing_drops.lock().map_err(|_| lock_error())?;
                split_datagram(&buf[..n], signing, &mut items, &mut drops)
            };
            self.skipped_bytes.fetch_add(
                u64::try_from(skipped).unwrap_or(u64::MAX),
                Ordering::Relaxed,
            );
            let answers = match self.vehicle.load(Ordering::Relaxed) {
                NOT_PINNED => items.iter().any(|i| matches!(i, Item::Frame(_))),
                v => items.iter().any(|i| {
                    let Item::Frame(raw) = i else { return false };
                    let autopilot_beat = raw.message_id() == HEARTBEAT_ID
                        && raw.component_id() == AUTOPILOT_COMPONENT;
                    if autopilot_beat && v == ANY_VEHICLE {
                        // The first autopilot heard is the vehicle from now on.
                        let id = raw.system_id();
                        self.vehicle.store(id, Ordering::Relaxed);
                        return true;
                    }
                    autopilot_beat && raw.system_id() == v
                }),
            };
            if self.inbound && answers {
                let mut peer = self.peer.lock().map_err(|_| lock_error())?;
                let mut beat = self.vehicle_beat.lock().map_err(|_| lock_error())?;
                let now = std::time::Instant::now();
                let pinned = self.vehicle.load(Ordering::Relaxed) != NOT_PINNED;
                match *peer {
                    Some(old) if pinned && old != from => {
                        // The vehicle moves only when its old address has gone quiet:
                        // a stranger repeating its heartbeat from elsewhere while the
                        // vehicle still beats from its address captures nothing.
                        if beat.is_some_and(|t| now.duration_since(t) < PIN_MOVE_AFTER) {
                            tracing::debug!(%old, stranger = %from, "a heartbeat as the vehicle from another address: ignored");
                        } else {
                            tracing::warn!(%old, new = %from, "the vehicle's heartbeat comes from a new address: answering there");
                            *peer = Some(from);
                            *beat = Some(now);
                        }
                    }
                    _ => {
                        *peer = Some(from);
                        *beat = Some(now);
                    }
                }
            }
            // Frames claiming the vehicle's system id from any address but the
            // vehicle's are an impostor's (a stranger, a replay): dropped here, their
            // bytes counted as skipped, so no stamp, fix or ack of theirs reaches the
            // monitor. Other systems' frames go on (the core counts them, serves none).
            let v = self.vehicle.load(Ordering::Relaxed);
            let peer = *self.peer.lock().map_err(|_| lock_error())?;
            if v != NOT_PINNED && v != ANY_VEHICLE && peer.is_some_and(|p| p != from) {
                let mut impostor = 0usize;
                items.retain(|i| match i {
                    Item::Frame(raw) if raw.system_id() == v => {
                        impostor += raw_len(raw);
                        false
                    }
                    _ => true,
                });
                self.skipped_bytes.fetch_add(
                    u64::try_from(impostor).unwrap_or(u64::MAX),
                    Ordering::Relaxed,
                );
            }
            self.pending.lock().map_err(|_| lock_error())?.extend(items);
        }
    }

    /// Send one whole frame in one datagram; `Ok(0)` when no peer is known yet.
    ///
    /// # Errors
    /// The socket's I/O error.
    pub(crate) async fn send(&self, frame: &[u8]) -> io::Result<usize> {
        let peer = *self.peer.lock().map_err(|_| lock_error())?;
        match peer {
            Some(peer) => self.socket.send_to(frame, peer).await,
            None => Ok(0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::MavHeader;
    use crate::link::dialect;
    use mavlink::MavlinkVersion;

    fn heartbeat_frame(version: MavlinkVersion, mode: u32) -> Vec<u8> {
        let hb = MavMessage::HEARTBEAT(dialect::HEARTBEAT_DATA {
            custom_mode: mode,
            mavtype: dialect::MavType::MAV_TYPE_QUADROTOR,
            autopilot: dialect::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: dialect::MavModeFlag::empty(),
            system_status: dialect::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        let h = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        let mut v = Vec::new();
        mavlink::write_versioned_msg(&mut v, version, h, &hb).unwrap();
        v
    }

    fn frames(items: &VecDeque<Item>) -> usize {
        items.iter().filter(|i| matches!(i, Item::Frame(_))).count()
    }

    #[test]
    fn frames_and_junk_of_one_datagram_are_split_and_counted() {
        let mut datagram = b"xx".to_vec();
        datagram.extend(heartbeat_frame(MavlinkVersion::V2, 1));
        datagram.extend(b"yyy");
        datagram.extend(heartbeat_frame(MavlinkVersion::V1, 2));
        let mut out = VecDeque::new();
        assert_eq!(datagram_items(&datagram, None, &mut out), 5);
        assert_eq!(frames(&out), 2);
    }

    #[test]
    fn a_partial_frame_at_the_end_is_dropped_with_the_datagram() {
        for magic in [0xFE, 0xFD] {
            let mut out = VecDeque::new();
            let junk = [0x01, 0x02, magic];
            assert_eq!(datagram_items(&junk, None, &mut out), 3);
            assert!(out.is_empty());
            let good = heartbeat_frame(MavlinkVersion::V2, 3);
            assert_eq!(datagram_items(&good, None, &mut out), 0);
            assert_eq!(frames(&out), 1);
        }
    }

    #[test]
    fn with_a_key_unsigned_frames_are_skipped() {
        let key = Signing::for_tests(&crate::link::transport::SigningKey::from_secret([9; 32]), 0);
        let mut out = VecDeque::new();
        let v2 = heartbeat_frame(MavlinkVersion::V2, 1);
        assert_eq!(datagram_items(&v2, Some(&key), &mut out), v2.len());
        assert!(out.is_empty());
    }
}
