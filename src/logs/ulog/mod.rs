//! PX4 ULog (`.ulg`) reader: one file held in memory in, an [`ImportedLog`] out.
//!
//! # The format
//!
//! As the PX4 Developer Guide specifies it ("ULog File Format",
//! <https://docs.px4.io/main/en/dev_log/ulog_file_format.html>; the struct names below
//! are the guide's), all little-endian:
//!
//! - **Header**, 16 bytes: the magic `55 4c 6f 67 01 12 35`, a version byte (any version
//!   is read, as the guide asks) and the logging start time (u64, µs).
//! - **Messages**, each `u16 msg_size` (payload bytes, header excluded), `u8 msg_type`,
//!   payload. The definitions section holds `B` (flag bits: `compat_flags[8]`,
//!   `incompat_flags[8]`, `appended_offsets[3]`; first message, at offset 16, possibly
//!   longer than its 40 bytes), `F` (a format, `name:type field;type[n] field;…`, where a
//!   type is a C basic type or another format, nested to any depth, usable before it is
//!   defined; fields named `_padding…` are alignment and, when last, are not written
//!   in data), `I` / `M` (information, single and multi, `key_len`, `"type name"` key,
//!   value), `P` (parameters) and `Q` (parameter defaults). The data section holds `A`
//!   (`add_logged_msg`: `multi_id`, `msg_id`, topic name), `R` (remove), `D` (`msg_id`
//!   then the topic's bytes), `L` / `C` (logged strings, plain and tagged), `S` (sync:
//!   the 8 magic bytes `2F 73 13 20 25 0C BB 12`, for a reader to recover by), `O`
//!   (dropout, ms), and again `I`, `M`, `P`. Every logged topic has a `timestamp`
//!   (µs since boot; u64 in practice, u32 / u16 too, u8 in ms, wrapping).
//! - **Appended data**: bit 0 of `incompat_flags[0]` says data was appended after the
//!   log was closed; each non-zero `appended_offsets[i]` is where a new stretch of data
//!   messages starts, the stretch before it possibly ending inside a message (that
//!   message is dropped). Any other incompatible bit means a change this reader does not
//!   understand: the guide requires refusing the file ([`ULogError::IncompatibleFlags`]).
//!
//! Topics and fields (PX4's `msg/*.msg`): `sensor_combined.accelerometer_m_s2` (body
//! FRD, ≈ (0, 0, −9.8) at rest), `accelerometer_timestamp_relative` (the accelerometer
//! sample is at `timestamp` + this; `INT32_MAX`, PX4's `RELATIVE_TIMESTAMP_INVALID`,
//! marks the accelerometer values invalid); `vehicle_gps_position` / `sensor_gps` (`SensorGps.msg`;
//! `lat`/`lon` in 1e-7 deg and `alt` in mm in older PX4, `latitude_deg`, `longitude_deg`,
//! `altitude_msl_m` in newer); `vehicle_attitude.q` (Hamilton w, x, y, z, body FRD to
//! NED); `vehicle_air_data.baro_pressure_pa`; `vehicle_status.nav_state` and
//! `arming_state` (`VehicleStatus.msg`); `vehicle_local_position.ref_lat/ref_lon/ref_alt`
//! with `xy_global`; `home_position`; `vehicle_global_position` (the estimator's fused
//! position, what PX4 streams as GLOBAL_POSITION_INT: `lat`, `lon` (deg, f64), `alt`
//! (m AMSL), and in older PX4 `vel_n`, `vel_e`, `vel_d` (m/s) and `yaw` (rad)) →
//! [`GlobalRecord`], the velocity (newer PX4) from `vehicle_local_position` `vx`,
//! `vy`, `vz` and the heading from its `heading` (older: `yaw`), nearest in time
//! within 1 s (none: velocity 0, heading `None`), the altitude above
//! home from `home_position.alt` (else the local origin's `ref_alt`; neither: 0).
//! Fields are found by name in the `F` definitions,
//! so the layout differences across PX4 versions need no version table.
//!
//! # Reading corrupt files
//!
//! Every message is checked before it is believed: its type must be one of the above,
//! its size must fit its type (a `D`'s size must match its topic's format, with or
//! without the trailing padding), and a variable-size message must be followed by a
//! plausible header. A message that fails is counted (`bad_records`, or `unknown_type`
//! for an unknown `msg_type` or `msg_id`) and skipped when the next header is sound;
//! otherwise the reader resyncs just past the next sync magic or at the next three
//! plausible messages in a row (logs without sync messages recover too), counting the
//! bytes it passes in `skipped_bytes`, and stops cleanly at the end when neither turns
//! up. A file cut inside a message sets `truncated`. Values
//! that are NaN, infinite or out of physical range are counted in `rejected_values` and
//! their sample dropped (an optional field — an accuracy, a DOP, a speed — becomes
//! `None` instead); PX4's "unset" zeros (DOP, accuracies) become `None` without a count.
//!
//! # Why a reader here rather than a crate
//!
//! crates.io has `px4-ulog` (0.6.1, MIT, repository `PX4/px4-ulog-rs`, formerly
//! Auterion's; depends on `byteorder` only; maintained) with a streaming and a full
//! parser that know appended data, `multi_id`, nested types and the incompatible flags.
//! It does not fit here: its library code can panic on malformed input (`panic!`,
//! `expect`, unchecked slicing of payloads), which this crate's lints forbid on any path
//! that reads outside data; on a malformed data record it stops and keeps the prefix,
//! with no resync on the sync magic; its full parser reads a path, not bytes; and it
//! counts neither skipped bytes, bad records nor rejected values, which [`ImportCounts`]
//! reports. What is needed — seven topics into the vocabulary, with counts — fits in
//! this module on `std`.
//!
//! # Counts
//!
//! `counts.records` has the channels `imu` (`sensor_combined`), `gnss`, `attitude`
//! (`vehicle_attitude`), `baro` (`vehicle_air_data`) and `global`
//! (`vehicle_global_position`), each over every `multi_id`
//! and counted before value checks, as pyulog counts (`len(data['timestamp'])` summed
//! over instances), and `counts.instances` per `multi_id`. Also, when present:
//! `vehicle_status`, `vehicle_local_position`, `home_position`, the GNSS topic not read
//! (`sensor_gps` or `vehicle_gps_position`), `dropout` and `dropout_ms` (`O` messages
//! and their total duration), `logged_string` (`L` and `C`), and `time_backwards`
//! (primary-instance records stamped earlier than the one before; the channels are
//! sorted by time, stably, so they come out in order).
//!
//! Layering: this module names only [`super`]'s types and [`crate::link::vocab`].

use std::collections::{BTreeMap, HashMap, HashSet};
use std::f64::consts::TAU;

use super::{
    ArmedChange, Autopilot, GlobalRecord, ImportCounts, ImportedLog, LogFormat, LogOrigin,
    ModeChange, boot_ms, nearest,
};
use crate::link::vocab::{
    AttitudeRecord, BaroRecord, FixType, GlobalPosition, GpsRaw, ImuRecord, ImuSource,
};

mod formats;
mod framing;
mod topics;

use formats::*;
use framing::*;
use topics::*;

/// The file magic (the first 7 bytes of the 16-byte header).
const MAGIC: [u8; 7] = [0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35];
/// The sync message's payload.
const SYNC_MAGIC: [u8; 8] = [0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12];
/// An ArduPilot DataFlash log starts with HEAD1, HEAD2 and the FMT message id.
const DATAFLASH_HEAD: [u8; 3] = [0xA3, 0x95, 0x80];
/// Magic, version, start time.
const FILE_HEADER_LEN: usize = 16;
/// `msg_size` (u16) and `msg_type` (u8).
const MSG_HEADER_LEN: usize = 3;
/// `compat_flags[8]`, `incompat_flags[8]`, `appended_offsets[3]` (u64).
const FLAG_BITS_LEN: usize = 40;
/// `incompat_flags[0]` bit 0: data appended (the only incompatible bit defined).
const INCOMPAT0_DATA_APPENDED: u8 = 1;
/// Longest topic name a plausible `A` or `F` has (PX4's are under 64 bytes).
const MAX_NAME_LEN: usize = 128;
/// Bytes of a text payload a plausibility check reads (keeps a resync scan linear).
const PROBE_TEXT_LEN: usize = 256;
/// Plausible messages in a row that a resync needs.
const RESYNC_CHAIN: usize = 3;
/// Deeper nesting of `F` types is refused (also stops circular definitions).
const MAX_NESTING: u32 = 32;
/// PX4's `RELATIVE_TIMESTAMP_INVALID` for `*_timestamp_relative` fields.
const RELATIVE_TIMESTAMP_INVALID: i64 = i32::MAX as i64;

/// Largest specific force accepted, m/s² (≈ 200 g, beyond any autopilot accelerometer).
const MAX_ACCEL_M_S2: f64 = 2000.0;
/// Altitude accepted for a GNSS fix, m (MSL or ellipsoid).
const GNSS_ALT_RANGE_M: (f64, f64) = (-2_000.0, 100_000.0);
/// Largest GNSS ground speed accepted, m/s.
const MAX_GNSS_SPEED_M_S: f64 = 1_000.0;
/// Largest accuracy / DOP accepted (m, m/s or unitless): beyond is not a measurement.
const MAX_ACCURACY: f64 = 1.0e6;
/// Static pressure accepted, Pa (10 hPa to 1300 hPa, as the DataFlash reader).
const PRESSURE_RANGE_PA: (f64, f64) = (1_000.0, 130_000.0);
/// A logged attitude quaternion's norm must be within this of 1.
const QUATERNION_NORM_TOLERANCE: f64 = 0.1;

/// One incompatible flag bit that this reader does not know.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FlagBit {
    /// Index into `incompat_flags` (0–7).
    pub byte: u8,
    /// Bit within that byte (0 = least significant).
    pub bit: u8,
}

/// Why a file could not be read as ULog at all (damage inside a readable file is
/// counted in [`ImportCounts`] instead).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ULogError {
    /// No bytes.
    #[error("empty input: no ULog header")]
    Empty,
    /// An ArduPilot DataFlash log (`.bin`), not ULog.
    #[error(
        "not a ULog file: an ArduPilot DataFlash header (0xA3 0x95 0x80) was seen; read it as DataFlash"
    )]
    DataFlash,
    /// The bytes do not start with the ULog magic.
    #[error(
        "not a ULog file: it starts with {first_bytes}, not the ULog magic 55 4c 6f 67 01 12 35"
    )]
    NotULog {
        /// The first bytes seen (up to 8), in hex.
        first_bytes: String,
    },
    /// The file ends inside the 16-byte header.
    #[error("the file ends inside the 16-byte ULog header ({len} bytes)")]
    TooShort {
        /// The file's length, bytes.
        len: usize,
    },
    /// The flag-bits message sets incompatible bits this reader does not know: the
    /// format guide requires refusing the log.
    #[error("the log sets incompatible flag bits this reader does not know ({}); it cannot be read safely", describe_bits(.unknown))]
    IncompatibleFlags {
        /// The unknown bits.
        unknown: Vec<FlagBit>,
    },
}

fn describe_bits(bits: &[FlagBit]) -> String {
    bits.iter()
        .map(|b| format!("incompat_flags[{}] bit {}", b.byte, b.bit))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The file starts like a ULog log: the magic, a version byte and the start time.
#[must_use]
pub fn looks_like(bytes: &[u8]) -> bool {
    bytes.len() >= FILE_HEADER_LEN && bytes.starts_with(&MAGIC)
}

/// Reads one ULog file held in memory: the primary instance (`multi_id` 0) of each
/// sensor into the vocabulary, every instance counted, in time order.
///
/// # Errors
///
/// [`ULogError`] when the bytes are not a ULog file (empty, a DataFlash log, another
/// magic, shorter than the header) or set incompatible flag bits this reader does not
/// know. Damage after the header is counted in [`ImportCounts`], never an error.
pub fn read(bytes: &[u8]) -> Result<ImportedLog, ULogError> {
    check_file_header(bytes)?;
    let mut reader = Reader::new(bytes);
    reader.run()?;
    Ok(reader.finish())
}

fn check_file_header(bytes: &[u8]) -> Result<(), ULogError> {
    if bytes.is_empty() {
        return Err(ULogError::Empty);
    }
    if bytes.starts_with(&DATAFLASH_HEAD) {
        return Err(ULogError::DataFlash);
    }
    let n = bytes.len().min(MAGIC.len());
    if bytes.get(..n) != MAGIC.get(..n) {
        let first_bytes = bytes
            .iter()
            .take(8)
            .map(|b| format!("{b:02x}"))
            .collect::<Vec<_>>()
            .join(" ");
        return Err(ULogError::NotULog { first_bytes });
    }
    if bytes.len() < FILE_HEADER_LEN {
        return Err(ULogError::TooShort { len: bytes.len() });
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::indexing_slicing)]
mod tests;
