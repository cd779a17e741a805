//! The one replay loop: every record of a [`RecordSource`] — a tlog's MAVLink frames
//! ([`TlogReader`]) or a flight log's vocabulary records ([`TimelineSource`], from
//! `crate::logs`) — in order, is handed to a [`RecordSink`] with two times — the
//! record's own timestamp and the replay's monotonic time (the largest record time so
//! far). Everything that replays a recording goes through here: the report of `driftguard replay` ([`TelemetryTap`], the same
//! telemetry conversion as a live link) and the monitor's daemon core
//! (`daemon::replay_into`, which must never see its time go backwards).
//!
//! Time: the record timestamp (µs, link-id bits masked). A live run that wants its
//! replay to be identical must therefore tick with the same 4 µs-quantised time it
//! records (`now_us & !3`, see [`timestamp_with_link`](super::tlog::timestamp_with_link));
//! a record earlier than the previous one is counted in
//! [`ReplayCounts::timestamps_backwards`] and still delivered (tlogs from several
//! links interleave slightly out of order).

use std::collections::BTreeMap;
use std::io::Read;

use super::telemetry::{DecodeStats, Decoded, TelemetryDecoder, TelemetryError};
use super::tlog::{SkipCounts, TlogEntry, TlogError, TlogReader};
use super::vocab::{GpsRaw, TargetSystem, Telemetry, TimedTelemetry};
use crate::time::MonitorUs;

/// What one record carries.
#[derive(Debug, Clone, Copy)]
pub enum Item<'a> {
    /// A MAVLink frame of a recording (decoded by the sink).
    Frame(&'a TlogEntry),
    /// A validated vocabulary record of a source that is not MAVLink.
    Telemetry(&'a Telemetry),
}

/// One record of a replay.
#[derive(Debug, Clone, Copy)]
pub struct Record<'a> {
    /// The record's timestamp (µs, link-id bits masked), as stored.
    pub time_us: u64,
    /// The replay's time, the monitor's clock of a replay: the largest record time
    /// so far (never goes backwards).
    pub now_us: MonitorUs,
    /// The record.
    pub item: Item<'a>,
}

/// An owned record, as a source yields it.
#[derive(Debug, Clone)]
pub enum Recorded {
    /// A MAVLink frame with its tlog timestamp.
    Frame(TlogEntry),
    /// A vocabulary record with its time.
    Telemetry(TimedTelemetry),
}

/// Where records come from, in order.
pub trait RecordSource {
    /// The next record, `None` at the end.
    ///
    /// # Errors
    /// [`TlogError`] when reading fails (bad content is counted, never an error).
    fn next_record(&mut self) -> Result<Option<Recorded>, TlogError>;
    /// Records read so far.
    fn records(&self) -> u64;
    /// What was skipped (a tlog's bad frames; none for other sources).
    fn skipped(&self) -> SkipCounts {
        SkipCounts::default()
    }
}

impl<R: Read> RecordSource for TlogReader<R> {
    fn next_record(&mut self) -> Result<Option<Recorded>, TlogError> {
        Ok(self.next_entry()?.map(Recorded::Frame))
    }
    fn records(&self) -> u64 {
        TlogReader::records(self)
    }
    fn skipped(&self) -> SkipCounts {
        TlogReader::skipped(self)
    }
}

/// A flight log's timeline ([`crate::logs::ImportedLog::timeline`]) as a source.
#[derive(Debug)]
pub struct TimelineSource {
    records: std::vec::IntoIter<TimedTelemetry>,
    read: u64,
}

impl TimelineSource {
    /// The records of `timeline`, in its order.
    #[must_use]
    pub fn new(timeline: Vec<TimedTelemetry>) -> Self {
        Self {
            records: timeline.into_iter(),
            read: 0,
        }
    }
}

impl RecordSource for TimelineSource {
    fn next_record(&mut self) -> Result<Option<Recorded>, TlogError> {
        let next = self.records.next();
        if next.is_some() {
            self.read += 1;
        }
        Ok(next.map(Recorded::Telemetry))
    }
    fn records(&self) -> u64 {
        self.read
    }
}

/// Receives the records of a replay in file order.
pub trait RecordSink {
    /// What the sink can fail with (stops the replay).
    type Error;
    /// One record.
    ///
    /// # Errors
    /// The sink's own; the replay stops and returns it.
    fn on_record(&mut self, record: &Record<'_>) -> Result<(), Self::Error>;
}

/// What the replay loop counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayCounts {
    /// Records decoded from the file.
    pub records: u64,
    /// What the tlog reader skipped.
    pub skipped: SkipCounts,
    /// Records whose timestamp is earlier than the previous record's.
    pub timestamps_backwards: u64,
    /// First and last record time (µs), if any record.
    pub time_span_us: Option<(u64, u64)>,
}

/// Why a replay stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError<E> {
    /// Reading the file failed (bad content is counted, never an error).
    #[error(transparent)]
    Read(#[from] TlogError),
    /// The sink failed.
    #[error(transparent)]
    Sink(E),
}

/// Replay every record of `reader` into `sink`.
///
/// # Errors
/// [`ReplayError::Read`] when reading fails, [`ReplayError::Sink`] when the sink does.
pub fn replay<R: RecordSource, S: RecordSink>(
    reader: &mut R,
    sink: &mut S,
) -> Result<ReplayCounts, ReplayError<S::Error>> {
    let mut last_us: Option<u64> = None;
    let mut first_us: Option<u64> = None;
    let mut max_us = 0u64;
    let mut backwards = 0u64;
    while let Some(recorded) = reader.next_record()? {
        let (time_us, item) = match &recorded {
            Recorded::Frame(entry) => (entry.time_us(), Item::Frame(entry)),
            Recorded::Telemetry(t) => (t.time_us, Item::Telemetry(&t.telemetry)),
        };
        if last_us.is_some_and(|l| time_us < l) {
            backwards += 1;
        }
        last_us = Some(time_us);
        first_us.get_or_insert(time_us);
        max_us = max_us.max(time_us);
        let record = Record {
            time_us,
            now_us: MonitorUs::from_us(max_us),
            item,
        };
        sink.on_record(&record).map_err(ReplayError::Sink)?;
    }
    Ok(ReplayCounts {
        records: reader.records(),
        skipped: reader.skipped(),
        timestamps_backwards: backwards,
        time_span_us: first_us.zip(last_us),
    })
}

/// Whether a recording holds frames of a companion (component 191, ours): a
/// `driftguard monitor --record` tlog, whose replay must re-run the live session's
/// requests and commands to give its decision log byte for byte. A third party's log
/// holds none, and is replayed passively (nothing is asked of the autopilot).
///
/// # Errors
/// [`TlogError::Io`] when reading fails.
pub fn recorded_by_companion<R: Read>(reader: &mut TlogReader<R>) -> Result<bool, TlogError> {
    while let Some(entry) = reader.next_entry()? {
        if entry.header.component_id == super::vocab::COMPANION_COMPONENT_ID {
            return Ok(true);
        }
    }
    Ok(false)
}

/// One GNSS fix seen in a replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixRecord {
    /// Record time (µs).
    pub now_us: u64,
    /// The fix.
    pub fix: GpsRaw,
}

/// A sink that runs the telemetry conversion over every record and keeps the GNSS
/// fixes, counts fix types and keeps the first rejections.
#[derive(Debug, Clone)]
pub struct TelemetryTap {
    decoder: TelemetryDecoder,
    /// Every GPS_RAW_INT of the target system, in order.
    pub fixes: Vec<FixRecord>,
    /// Fixes by [`FixType::name`](super::vocab::FixType::name).
    pub fix_types: BTreeMap<&'static str, u64>,
    /// Rejections, as one-line messages, in order (first 100 kept).
    pub rejections: Vec<(u64, String)>,
}

/// At most this many rejection messages are kept by [`TelemetryTap`].
pub const MAX_KEPT_REJECTIONS: usize = 100;

impl TelemetryTap {
    /// A tap listening to `target`.
    #[must_use]
    pub fn new(target: TargetSystem) -> Self {
        Self {
            decoder: TelemetryDecoder::new(target),
            fixes: Vec::new(),
            fix_types: BTreeMap::new(),
            rejections: Vec::new(),
        }
    }

    /// What the telemetry decoder counted.
    #[must_use]
    pub fn decode_stats(&self) -> &DecodeStats {
        self.decoder.stats()
    }

    /// The system id listened to (configured or locked on).
    #[must_use]
    pub fn target_system(&self) -> Option<u8> {
        self.decoder.target_system()
    }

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

    fn on_rejected(&mut self, now_us: u64, error: &TelemetryError) {
        if self.rejections.len() < MAX_KEPT_REJECTIONS {
            self.rejections.push((now_us, error.to_string()));
        }
    }
}

impl RecordSink for TelemetryTap {
    type Error = std::convert::Infallible;

    fn on_record(&mut self, record: &Record<'_>) -> Result<(), Self::Error> {
        let now_us = record.time_us;
        let decoded = match record.item {
            Item::Frame(entry) => self.decoder.decode(&entry.header, &entry.message),
            Item::Telemetry(t) => Ok(Decoded::Telemetry(t.clone())),
        };
        match decoded {
            Ok(Decoded::Telemetry(Telemetry::GpsRaw(fix))) => {
                self.fixes.push(FixRecord { now_us, fix });
                *self.fix_types.entry(fix.fix_type.name()).or_insert(0) += 1;
            }
            Ok(_) => {}
            Err(e) => self.on_rejected(now_us, &e),
        }
        Ok(())
    }
}
