//! The replay loop: every record of a tlog goes through the same telemetry conversion
//! as a live link ([`super::telemetry::TelemetryDecoder`]) and each result is handed to
//! a [`TelemetrySink`]. Today the sink collects counts and GNSS fixes
//! ([`FixCollector`]); the monitor's tick implements the same trait later, so the loop
//! does not change when decisions are added.
//!
//! Time: the record timestamp (µs, link-id bits masked) is the `now` given to the sink.
//! A live run that wants its replay to be identical must therefore tick with the same
//! 4 µs-quantised time it records (`now_us & !3`, see
//! [`timestamp_with_link`](super::tlog::timestamp_with_link));
//! a record earlier than the previous one is counted in
//! [`ReplaySummary::timestamps_backwards`] and still delivered (tlogs from several
//! links interleave slightly out of order).

use std::collections::BTreeMap;
use std::io::Read;

use super::telemetry::{DecodeStats, Decoded, GpsRaw, Telemetry, TelemetryDecoder, TelemetryError};
use super::tlog::{SkipCounts, TlogError, TlogReader};

/// Receives the replayed telemetry in log order.
pub trait TelemetrySink {
    /// One validated telemetry item at record time `now_us`.
    fn on_telemetry(&mut self, now_us: u64, telemetry: &Telemetry);

    /// A message rejected by validation (it never reaches `on_telemetry`).
    fn on_rejected(&mut self, now_us: u64, error: &TelemetryError) {
        let _ = (now_us, error);
    }
}

/// Everything counted during a replay.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplaySummary {
    /// Records decoded from the file.
    pub records: u64,
    /// What the tlog reader skipped.
    pub skipped: SkipCounts,
    /// What the telemetry decoder counted.
    pub decode: DecodeStats,
    /// Records whose timestamp is earlier than the previous record's.
    pub timestamps_backwards: u64,
    /// First and last record time (µs), if any record.
    pub time_span_us: Option<(u64, u64)>,
    /// The system id listened to (configured or locked on).
    pub target_system: Option<u8>,
}

/// Replay every record of `reader` through `decoder` into `sink`.
///
/// # Errors
/// [`TlogError::Io`] only when reading fails; bad content is counted, never an error.
pub fn replay<R: Read, S: TelemetrySink>(
    reader: &mut TlogReader<R>,
    decoder: &mut TelemetryDecoder,
    sink: &mut S,
) -> Result<ReplaySummary, TlogError> {
    let mut last_us: Option<u64> = None;
    let mut first_us: Option<u64> = None;
    let mut backwards = 0u64;
    while let Some(entry) = reader.next_entry()? {
        let now_us = entry.time_us();
        if last_us.is_some_and(|l| now_us < l) {
            backwards += 1;
        }
        last_us = Some(now_us);
        first_us.get_or_insert(now_us);
        match decoder.decode(&entry.header, &entry.message) {
            Ok(Decoded::Telemetry(t)) => sink.on_telemetry(now_us, &t),
            Ok(Decoded::Ignored | Decoded::OtherSystem { .. }) => {}
            Err(e) => sink.on_rejected(now_us, &e),
        }
    }
    Ok(ReplaySummary {
        records: reader.records(),
        skipped: reader.skipped(),
        decode: decoder.stats().clone(),
        timestamps_backwards: backwards,
        time_span_us: first_us.zip(last_us),
        target_system: decoder.target_system(),
    })
}

/// One GNSS fix seen in a replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixRecord {
    /// Record time (µs).
    pub now_us: u64,
    /// The fix.
    pub fix: GpsRaw,
}

/// A sink that keeps the GNSS fixes and counts fix types and rejections.
#[derive(Debug, Clone, Default)]
pub struct FixCollector {
    /// Every GPS_RAW_INT of the target system, in order.
    pub fixes: Vec<FixRecord>,
    /// Fixes by [`FixType::name`](super::telemetry::FixType::name).
    pub fix_types: BTreeMap<&'static str, u64>,
    /// Rejections, as one-line messages, in order (first 100 kept).
    pub rejections: Vec<(u64, String)>,
}

/// At most this many rejection messages are kept by [`FixCollector`].
pub const MAX_KEPT_REJECTIONS: usize = 100;

impl FixCollector {
    /// Fixes with at least a 3D position.
    pub fn fixes_3d(&self) -> impl Iterator<Item = &FixRecord> {
        self.fixes.iter().filter(|f| f.fix.fix_type.is_3d())
    }

    /// Latitude/longitude bounds (deg) of the 3D fixes: (min lat, max lat, min lon, max lon).
    #[must_use]
    pub fn bounds_3d(&self) -> Option<(f64, f64, f64, f64)> {
        self.fixes_3d().fold(None, |acc, f| {
            let (la, lo) = (f.fix.lat_deg, f.fix.lon_deg);
            Some(match acc {
                None => (la, la, lo, lo),
                Some((a, b, c, d)) => (a.min(la), b.max(la), c.min(lo), d.max(lo)),
            })
        })
    }
}

impl TelemetrySink for FixCollector {
    fn on_telemetry(&mut self, now_us: u64, telemetry: &Telemetry) {
        if let Telemetry::GpsRaw(fix) = telemetry {
            self.fixes.push(FixRecord { now_us, fix: *fix });
            *self.fix_types.entry(fix.fix_type.name()).or_insert(0) += 1;
        }
    }

    fn on_rejected(&mut self, now_us: u64, error: &TelemetryError) {
        if self.rejections.len() < MAX_KEPT_REJECTIONS {
            self.rejections.push((now_us, error.to_string()));
        }
    }
}
