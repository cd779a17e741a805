//! MAVLink 2 signing with timestamps that survive a restart: we sign with our own
//! clock, above every timestamp used or accepted before (restored ones included), and
//! drop a signed frame at or below its stream's restored floor, after the crate has
//! verified its signature.

use std::time::Duration;

use mavlink::{MAVLinkMessageRaw, MAVLinkV2MessageRaw, SigningData};

use super::key::SigningKey;

/// MAVLink 2 signing timestamps are in units of 10 µs since 2015-01-01 00:00:00 UTC.
const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;

/// Now as a signing timestamp (0 if the clock is before 2015: a companion without a
/// real-time clock; the restored timestamp then keeps us monotonic).
fn signing_now() -> u64 {
    let us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX));
    us.saturating_sub(SIGNING_EPOCH_UNIX_S * 1_000_000) / 10
}

/// A duration in signing timestamp units (10 µs).
#[must_use]
pub fn signing_units(d: Duration) -> u64 {
    u64::try_from(d.as_micros() / 10).unwrap_or(u64::MAX)
}

/// The last accepted signing timestamp of one stream (link id, system, component).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreamTimestamp {
    /// The sender's signing link id.
    pub link_id: u8,
    /// The sender's system id (MAVLink 2 allows 32-bit ids).
    pub system_id: u32,
    /// The sender's component id.
    pub component_id: u8,
    /// The last timestamp accepted from it (10 µs since 2015).
    pub timestamp: u64,
}

/// A link's signing timestamps as persisted (the MAVLink signing guide's "store the
/// timestamp"): restored on start so a restarted monitor never signs with, nor
/// accepts, a timestamp at or below one used before
/// ([`Link::restore_signing`](super::Link::restore_signing)).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SigningTimestamps {
    /// Our signing link id.
    pub link_id: u8,
    /// Written at a clean shutdown (no margin needed on restore).
    pub clean_shutdown: bool,
    /// The latest timestamp we signed with or accepted (10 µs since 2015).
    pub local_timestamp: u64,
    /// Per stream, the latest timestamp accepted, in (link, system, component) order.
    pub streams: Vec<StreamTimestamp>,
}

type StreamKey = (u8, u32, u8);

#[derive(Debug, Default)]
pub(super) struct SigningClock {
    /// The latest timestamp we signed with or accepted.
    local: u64,
    /// Per stream, the latest accepted.
    streams: std::collections::BTreeMap<StreamKey, u64>,
    /// Per stream, the restored floor: a timestamp at or below it is a replay of a
    /// frame from before the restart.
    floors: std::collections::BTreeMap<StreamKey, u64>,
    /// The restored local timestamp (0: nothing restored).
    restored_local: u64,
    /// Signed frames dropped as replays (at or below a restored floor).
    pub(super) replays: u64,
    /// Changed since the last snapshot.
    pub(super) dirty: bool,
}

/// A link's signing: the key, the crate's verifier, and our own timestamp clock. The
/// mavlink crate (0.21) keeps its signing timestamps private (`SigningState` is
/// `pub(crate)`): they can be neither read nor seeded. So we sign with our own
/// timestamps (the crate's public `calculate_signature`), and check each incoming
/// signed frame, after the crate verified its signature, against the restored floors.
pub(crate) struct Signing {
    data: SigningData,
    key: [u8; 32],
    link_id: u8,
    clock: std::sync::Mutex<SigningClock>,
}

impl Signing {
    pub(super) fn new(key: &SigningKey, link_id: u8) -> Self {
        Self {
            data: SigningData::from_config(key.config(link_id)),
            key: key.0,
            link_id,
            clock: std::sync::Mutex::new(SigningClock::default()),
        }
    }

    /// A signing for unit tests of the datagram parser.
    #[cfg(test)]
    pub(crate) fn for_tests(key: &SigningKey, link_id: u8) -> Self {
        Self::new(key, link_id)
    }

    pub(super) fn clock(&self) -> std::sync::MutexGuard<'_, SigningClock> {
        match self.clock.lock() {
            Ok(c) => c,
            Err(p) => p.into_inner(),
        }
    }

    /// The crate's verifier (signature, per-stream order within this process).
    pub(crate) fn data(&self) -> &SigningData {
        &self.data
    }

    /// After the crate accepted `raw`: drop it if its timestamp is at or below the
    /// restored floor of its stream, or, for a stream not heard before the restart,
    /// more than a minute below our restored timestamp (the guide's rule for a new
    /// stream); else record it.
    pub(crate) fn admit(&self, raw: &MAVLinkMessageRaw) -> bool {
        let MAVLinkMessageRaw::V2(r) = raw else {
            return true;
        };
        if r.incompatibility_flags() & 0x01 == 0 {
            return true;
        }
        let ts = r.signature_timestamp();
        let key = (r.signature_link_id(), r.system_id(), r.component_id());
        let mut c = self.clock();
        let floor = match c.floors.get(&key) {
            Some(&f) => Some(f),
            None if c.restored_local > 0 => Some(
                c.restored_local
                    .saturating_sub(signing_units(Duration::from_secs(60))),
            ),
            None => None,
        };
        if floor.is_some_and(|f| ts <= f) {
            c.replays += 1;
            return false;
        }
        let last = c.streams.entry(key).or_insert(0);
        if ts > *last {
            *last = ts;
        }
        c.local = c.local.max(ts);
        c.dirty = true;
        true
    }

    /// Sign `raw` (serialised for signing) with a timestamp above every one used or
    /// accepted before, restored ones included (and at least the wall clock's).
    pub(super) fn sign(&self, raw: &mut MAVLinkV2MessageRaw) {
        let ts = {
            let mut c = self.clock();
            c.local = c.local.saturating_add(1).max(signing_now());
            c.dirty = true;
            c.local
        };
        raw.signature_timestamp_bytes_mut()
            .copy_from_slice(&ts.to_le_bytes()[..6]);
        *raw.signature_link_id_mut() = self.link_id;
        let mut sig = [0u8; 6];
        raw.calculate_signature(&self.key, &mut sig);
        raw.signature_value_mut().copy_from_slice(&sig);
    }

    pub(super) fn snapshot(&self, clean_shutdown: bool) -> SigningTimestamps {
        let mut c = self.clock();
        c.dirty = false;
        // A stream restored but not heard since keeps its floor.
        let mut streams = c.floors.clone();
        for (k, v) in &c.streams {
            let e = streams.entry(*k).or_insert(0);
            *e = (*e).max(*v);
        }
        SigningTimestamps {
            link_id: self.link_id,
            clean_shutdown,
            local_timestamp: c.local.max(c.restored_local),
            streams: streams
                .into_iter()
                .map(
                    |((link_id, system_id, component_id), timestamp)| StreamTimestamp {
                        link_id,
                        system_id,
                        component_id,
                        timestamp,
                    },
                )
                .collect(),
        }
    }

    pub(super) fn restore(&self, saved: &SigningTimestamps, margin: u64) {
        let margin = if saved.clean_shutdown { 0 } else { margin };
        let mut c = self.clock();
        c.restored_local = saved.local_timestamp.saturating_add(margin).max(1);
        c.local = c.local.max(c.restored_local);
        for s in &saved.streams {
            let floor = s.timestamp.saturating_add(margin);
            let e = c
                .floors
                .entry((s.link_id, s.system_id, s.component_id))
                .or_insert(0);
            *e = (*e).max(floor);
        }
        c.dirty = true;
    }
}
