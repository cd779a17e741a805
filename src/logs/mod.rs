//! Flight logs in: the autopilot's own logs (ArduPilot DataFlash `.bin`, PX4 ULog
//! `.ulg`) read into the link's vocabulary ([`crate::link::vocab`]), the same records
//! the MAVLink decoder produces, so that a recorded flight enters the brain through
//! the same door as a live link (`docs/architecture.md`).
//!
//! A reader turns one file into an [`ImportedLog`]: time-ordered channels of
//! vocabulary records for the primary instance of each sensor (IMU, GNSS, attitude,
//! barometer), the autopilot's own fused position estimate (what it streams as
//! GLOBAL_POSITION_INT) when the log records one, the flight modes and arming
//! changes, the EKF origin when the log has one, and [`ImportCounts`] — every record of every instance counted by kind, and every
//! byte or record that could not be read counted and named (never a panic, never a
//! silent zero).
//!
//! [`attack`] writes the SITL spoofer's attacks into a log's fixes; [`timeline`] turns
//! a log into what its autopilot would have streamed.
//!
//! Layering: this module imports only the vocabulary, and [`attack`] the SITL's
//! spoofer and frames (checked by `scripts/ci/10-layering.sh`); it never names a
//! MAVLink type.

pub mod attack;
pub mod dataflash;
pub mod timeline;
pub mod ulog;

use std::collections::BTreeMap;
use std::path::Path;

use crate::link::vocab::{AttitudeRecord, BaroRecord, GlobalPosition, GpsRaw, ImuRecord};

pub use crate::link::vocab::TimedTelemetry;

/// Why a flight log cannot be read (one line each, naming the format seen).
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The file cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        source: std::io::Error,
    },
    /// Read as DataFlash, and it is not a readable one.
    #[error("ArduPilot DataFlash: {0}")]
    DataFlash(#[from] dataflash::DataFlashError),
    /// Read as ULog, and it is not a readable one.
    #[error("PX4 ULog: {0}")]
    ULog(#[from] ulog::ULogError),
    /// Neither format.
    #[error(
        "not an ArduPilot DataFlash (.bin) or PX4 ULog (.ulg) log: it starts with {head} ({seen})"
    )]
    Unknown {
        /// The first bytes, in hex.
        head: String,
        /// What they look like.
        seen: &'static str,
    },
}

/// The format of `bytes`, by their first bytes, if it is a flight log at all.
#[must_use]
pub fn sniff(bytes: &[u8]) -> Option<LogFormat> {
    if ulog::looks_like(bytes) {
        Some(LogFormat::ULog)
    } else if dataflash::looks_like(bytes) {
        Some(LogFormat::DataFlash)
    } else {
        None
    }
}

/// Read a flight log from its bytes, in the format they show.
///
/// # Errors
/// [`LogError`] naming the format seen when the bytes are not a readable log.
pub fn read(bytes: &[u8]) -> Result<ImportedLog, LogError> {
    match sniff(bytes) {
        Some(LogFormat::ULog) => Ok(ulog::read(bytes)?),
        Some(LogFormat::DataFlash) => Ok(dataflash::read(bytes)?),
        // A DataFlash log whose first record is damaged still reads (the reader
        // resynchronises); anything else is named.
        None if bytes.starts_with(&[0xA3, 0x95]) => Ok(dataflash::read(bytes)?),
        None if bytes.starts_with(b"ULog") => Ok(ulog::read(bytes)?),
        None => Err(unknown(bytes)),
    }
}

/// Read the flight log at `path`.
///
/// # Errors
/// [`LogError::Io`], or as [`read`].
pub fn open(path: &Path) -> Result<ImportedLog, LogError> {
    let bytes = std::fs::read(path).map_err(|source| LogError::Io {
        path: path.display().to_string(),
        source,
    })?;
    read(&bytes)
}

fn unknown(bytes: &[u8]) -> LogError {
    let head: Vec<String> = bytes.iter().take(8).map(|b| format!("{b:02x}")).collect();
    let seen = if bytes.is_empty() {
        "an empty file"
    } else if bytes.len() >= 8 && bytes.iter().take(64).all(|b| b.is_ascii()) {
        "text"
    } else if matches!(bytes.get(8), Some(0xFD | 0xFE)) {
        "perhaps a tlog: replay reads those too, by their .tlog name"
    } else {
        "unknown binary"
    };
    LogError::Unknown {
        head: if head.is_empty() {
            "nothing".to_owned()
        } else {
            head.join(" ")
        },
        seen,
    }
}

/// The format a file was read as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum LogFormat {
    /// ArduPilot DataFlash binary log (`.bin`): self-describing FMT records.
    DataFlash,
    /// PX4 ULog (`.ulg`).
    ULog,
}

impl LogFormat {
    /// Short name for reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::DataFlash => "dataflash",
            Self::ULog => "ulog",
        }
    }
}

/// Which autopilot family wrote the log (from its firmware string, or the format).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Autopilot {
    /// ArduPilot (ArduCopter, ArduPlane, ...).
    ArduPilot,
    /// PX4.
    Px4,
}

/// A flight-mode change as the log records it.
#[derive(Debug, Clone, PartialEq)]
pub struct ModeChange {
    /// Time since boot, µs.
    pub time_us: u64,
    /// The autopilot's custom mode number (ArduPilot's mode number; PX4's
    /// `vehicle_status.nav_state`).
    pub custom_mode: u32,
    /// The mode's name when the log says it (may be empty).
    pub name: String,
}

/// An arming-state change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ArmedChange {
    /// Time since boot, µs.
    pub time_us: u64,
    /// Armed from then on.
    pub armed: bool,
}

/// The autopilot's EKF origin (or home) as the log records it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogOrigin {
    /// Time since boot, µs.
    pub time_us: u64,
    /// Latitude (deg).
    pub lat_deg: f64,
    /// Longitude (deg).
    pub lon_deg: f64,
    /// Altitude above mean sea level (m).
    pub alt_msl_m: f64,
}

/// One record of the autopilot's fused position estimate: the vocabulary's
/// [`GlobalPosition`] and its time since boot in µs.
///
/// GLOBAL_POSITION_INT stamps in ms on a u32 (`time_boot_ms`, saturated here at
/// `u32::MAX`), which a log stamped on the UNIX clock overflows; `time_us` keeps the
/// log's own time, from which the timeline makes the wire stamp after moving the log
/// back to boot time ([`timeline`]'s module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalRecord {
    /// Time since boot, µs (the log's stamp).
    pub time_us: u64,
    /// The estimate; `time_boot_ms` = `time_us` / 1000, saturated.
    pub position: GlobalPosition,
}

/// `time_boot_ms` of a time in µs: whole ms, saturated at `u32::MAX`.
#[must_use]
pub fn boot_ms(time_us: u64) -> u32 {
    u32::try_from(time_us / 1_000).unwrap_or(u32::MAX)
}

/// How far in time (µs) a value read from another record (a velocity, a heading)
/// may be from the estimate it completes.
const NEAREST_MAX_US: u64 = 1_000_000;

/// The record of `sorted` (by `time`) nearest `t_us`, within [`NEAREST_MAX_US`].
fn nearest<T>(sorted: &[T], t_us: u64, time: impl Fn(&T) -> u64) -> Option<&T> {
    let i = sorted.partition_point(|r| time(r) < t_us);
    let after = sorted.get(i);
    let before = i.checked_sub(1).and_then(|j| sorted.get(j));
    let gap = |r: &T| time(r).abs_diff(t_us);
    match (before, after) {
        (Some(b), Some(a)) => Some(if gap(b) <= gap(a) { b } else { a }),
        (b, a) => b.or(a),
    }
    .filter(|r| gap(r) <= NEAREST_MAX_US)
}

/// What a reader saw: records by kind (all instances), and what it could not read.
///
/// The kind keys are the sensor channels `imu`, `gnss`, `attitude`, `baro` (counted
/// over every instance, as pymavlink's DFReader / pyulog count the messages) plus
/// any other message name the reader counts; `instances` gives, per channel, the
/// records per instance.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ImportCounts {
    /// Records per channel, all instances.
    pub records: BTreeMap<String, u64>,
    /// Records per channel and instance.
    pub instances: BTreeMap<String, BTreeMap<u8, u64>>,
    /// Bytes skipped while looking for the next record header (corrupt data).
    pub skipped_bytes: u64,
    /// Records whose type has no format definition.
    pub unknown_type: u64,
    /// Records that failed to decode (bad length, bad field) and were dropped.
    pub bad_records: u64,
    /// Sensor values rejected (NaN, infinite, out of range) before the vocabulary.
    pub rejected_values: u64,
    /// The file ends inside a record.
    pub truncated: bool,
}

/// One flight log, read: the vocabulary records of its primary sensors, in time order.
#[derive(Debug, Clone)]
pub struct ImportedLog {
    /// The format it was read as.
    pub format: LogFormat,
    /// Who wrote it.
    pub autopilot: Autopilot,
    /// The firmware / system string if the log carries one (e.g. "ArduCopter V3.3-dev").
    pub firmware: Option<String>,
    /// The primary IMU's samples (source [`crate::link::vocab::ImuSource::FlightLog`]).
    pub imu: Vec<ImuRecord>,
    /// The primary GNSS receiver's fixes (every fix, whatever its fix type).
    pub gnss: Vec<GpsRaw>,
    /// The autopilot's attitude estimate.
    pub attitude: Vec<AttitudeRecord>,
    /// The primary barometer.
    pub baro: Vec<BaroRecord>,
    /// The autopilot's fused position estimate (GLOBAL_POSITION_INT), in time order;
    /// empty when the log has none.
    pub global: Vec<GlobalRecord>,
    /// Flight-mode changes.
    pub modes: Vec<ModeChange>,
    /// Arming changes.
    pub armed: Vec<ArmedChange>,
    /// The EKF origin, when the log records one.
    pub origin: Option<LogOrigin>,
    /// What was read and what could not be.
    pub counts: ImportCounts,
}

/// Real-data tests' check of [`ImportedLog::global`]: non-empty, in time order, every
/// record within `max_m` (horizontally and vertically) of the first 3-D fix; returns
/// how many records carry a velocity and a heading.
#[cfg(test)]
fn assert_global_near_first_fix(log: &ImportedLog, max_m: f64, name: &str) -> (usize, usize) {
    assert!(!log.global.is_empty(), "{name}: no global position");
    assert!(log.global.windows(2).all(|w| w[0].time_us <= w[1].time_us));
    let fix = log.gnss.iter().find(|f| f.fix_type.is_3d()).unwrap();
    // Equirectangular: ample at a kilometre.
    let m_per_deg = 111_320.0;
    for g in &log.global {
        let p = &g.position;
        assert_eq!(p.time_boot_ms, boot_ms(g.time_us));
        let dn = (p.lat_deg - fix.lat_deg) * m_per_deg;
        let de = (p.lon_deg - fix.lon_deg) * m_per_deg * fix.lat_deg.to_radians().cos();
        let du = p.alt_msl_m - fix.alt_msl_m;
        assert!(
            dn.hypot(de) < max_m && du.abs() < max_m && p.relative_alt_m.abs() < max_m,
            "{name}: {p:?} vs the first fix {fix:?}"
        );
    }
    let moving = log
        .global
        .iter()
        .filter(|g| g.position.vn_m_s != 0.0 || g.position.ve_m_s != 0.0)
        .count();
    let headed = log
        .global
        .iter()
        .filter(|g| g.position.heading_deg.is_some())
        .count();
    eprintln!(
        "{name}: {} global positions ({} records), {moving} with a velocity, {headed} with a heading",
        log.global.len(),
        log.counts.records.get("global").copied().unwrap_or(0)
    );
    (moving, headed)
}
