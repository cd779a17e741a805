//! ArduPilot DataFlash (`.bin`) logs read into the link's vocabulary.
//!
//! # The format
//!
//! A DataFlash log is a sequence of records, each `0xA3 0x95 <type>` followed by a
//! payload whose layout the log itself declares: type 128 (`FMT`) records carry
//! `Type u8, Length u8, Name char[4], Format char[16], Columns char[64]`, where
//! `Length` counts the whole record including its 3-byte header, `Format` has one
//! character per column and `Columns` names them, comma-separated. Everything is
//! little-endian and packed. The format characters (ArduPilot
//! `libraries/AP_Logger/LogStructure.h`, the comment above `struct UnitStructure`;
//! the scale factors as pymavlink's `DFReader.py` `FORMAT_TO_STRUCT` applies them):
//!
//! | char | type | value |
//! |---|---|---|
//! | `b` `B` `h` `H` `i` `I` `q` `Q` | i8 u8 i16 u16 i32 u32 i64 u64 | as is |
//! | `f` `d` | f32 f64 | as is |
//! | `g` | IEEE half float (newer logs) | as is |
//! | `n` `N` `Z` | char\[4\] char\[16\] char\[64\] | text, NUL-padded |
//! | `a` | i16\[32\] | not read here |
//! | `c` `C` | i16 u16 | × 0.01 |
//! | `e` `E` | i32 u32 | × 0.01 |
//! | `L` | i32 | × 1e-7 (degrees of latitude / longitude) |
//! | `M` | u8 | flight-mode number |
//!
//! `FMTU`, `UNIT` and `MULT` records (units and multipliers for display) are framed
//! and passed over like any other record: the format characters above already give
//! SI values for every field read here.
//!
//! # What is read
//!
//! The primary instance (0) of each sensor becomes vocabulary records; every instance
//! is counted in [`ImportCounts`]. Old logs (ArduPilot ≤ 3.3) name instances in the
//! message (`IMU`, `IMU2`, `IMU3`; `GPS`, `GPS2`; `BARO`, `BAR2`, `BAR3`; `GPA`,
//! `GPA2`), newer ones add an `I` column to one message; both are handled.
//!
//! - Time: `TimeUS` (µs since boot), else `TimeMS` × 1000. ArduPilot ≤ 3.3 `GPS`
//!   records carry the GPS time of week in `TimeMS` and the boot time (ms) in `T`:
//!   there `T` is used. Records with no time column (`MODE` and `EV` of ArduPilot
//!   ≤ 3.3) take the time of the latest primary IMU, attitude or barometer record
//!   before them (the first such record's time when they come before any).
//! - `IMU` `AccX/AccY/AccZ` (m/s², body FRD) → [`ImuRecord`] ([`ImuSource::FlightLog`]).
//! - `GPS` `Status` (AP_GPS `GPS_Status`: 0 no GPS … 6 RTK fixed) → [`FixType`];
//!   `Lat`, `Lng` (deg), `Alt` (m MSL), `Spd` (m/s), `GCrs` (deg), `NSats`, `HDop`
//!   → [`GpsRaw`]. `HAcc`, `VAcc`, `SAcc` of the `GPA` record with the same instance
//!   and time fill the accuracies; AP_GPS logs 0 where the receiver reports none,
//!   which is read as `None`.
//! - `ATT` `Roll`, `Pitch`, `Yaw` (deg) → [`AttitudeRecord`] in radians, the yaw (a
//!   heading, clockwise from north) wrapped into (−π, π] as MAVLink's ATTITUDE has it.
//! - `BARO` `Press` (Pa) → [`BaroRecord`] in hPa.
//! - `MODE` `ModeNum` (else `Mode`) → [`ModeChange`], named from ArduCopter's or
//!   ArduPlane's mode table (`ArduCopter/mode.h`, `ArduPlane/mode.h`, `enum Number`)
//!   as the firmware string in a `MSG` record (or `VER.FWS`) says.
//! - Arming: `ARM.ArmState` when the log has `ARM` records, else `EV` ids 10
//!   (DATA_ARMED) and 11 (DATA_DISARMED) of AP_Logger's `LogEvent`.
//! - `ORGN` (Type 0 = EKF origin, else 1 = AHRS home) → [`LogOrigin`].
//! - `POS` (the AHRS's fused position, what ArduPilot streams as GLOBAL_POSITION_INT)
//!   `Lat`, `Lng` (deg), `Alt` (m MSL), and above home `RelHomeAlt` (ArduPilot ≥ 4.0;
//!   older logs `RelAlt`; else `RelOriginAlt`; a `POS` with none of them is read
//!   above the origin, or as 0 without one) → [`GlobalRecord`]. POS carries no
//!   velocity: the EKF's `VN`, `VE`, `VD` (m/s, NED) come from the `XKF1` (EKF3),
//!   `NKF1` (EKF2) or `EKF1` (EKF1) record of core 0 nearest in time — of whichever of
//!   the three the log has most of, since the log does not say which one the AHRS
//!   used — and the heading from the nearest `ATT` yaw; none within
//!   1 s gives velocity 0 (the record still carries the position,
//!   which is what it is read for) and heading `None`. Logs of ArduPilot ≤ 3.3 (the
//!   2014 ones here) have no `POS`: their `global` is empty.
//!
//! # Damage
//!
//! A record is accepted when its header names a type with a known format, it ends
//! inside the file, and another header (or the end of the data: no header anywhere
//! after it) follows. Anything else is passed over one byte at a time up to the next
//! header and counted in `skipped_bytes`; a header of a type with no format, met
//! right after an accepted record, counts in `unknown_type`. A file that ends inside
//! a record (or inside a header) is `truncated`. Sensor values that are not finite or
//! out of physical range count in `rejected_values` (one per record) and the record
//! is dropped; records with time 0, going backwards, or a lone jump ahead that the
//! next record contradicts count in `bad_records` and are dropped. `counts.records`
//! counts every record framed, before any of these checks, as pymavlink's DFReader
//! counts messages (`scripts/logs_crosscheck.py` compares the two).
//!
//! # Why a reader here
//!
//! crates.io has `ardupilot-binlog` (0.2, MIT/Apache-2.0), a generic record iterator:
//! it reports neither the bytes it skips nor a cut final record, stops after a fixed
//! number of consecutive errors, leaves `L` fields unscaled, and leaves instances
//! (`IMU2` vs `IMU` with `I`) and the old GPS time columns to the caller — the parts
//! this module is about. No crate is published as `dataflash` or `ardupilot`. The
//! framing is a few dozen lines; owning it keeps every count the cross-check compares
//! under this module's control, with no dependency.

use super::{
    ArmedChange, Autopilot, GlobalRecord, ImportCounts, ImportedLog, LogFormat, LogOrigin,
    ModeChange, boot_ms, nearest,
};
use crate::link::vocab::{
    AttitudeRecord, BaroRecord, FixType, GlobalPosition, GpsRaw, ImuRecord, ImuSource,
};
use std::collections::BTreeMap;
use std::fmt;

mod channels;
mod events;
mod fields;
mod framing;

use channels::*;
use events::*;
use fields::*;
use framing::*;

/// First byte of every record header (LogStructure.h `HEAD_BYTE1`).
const HEAD1: u8 = 0xA3;
/// Second byte of every record header (`HEAD_BYTE2`).
const HEAD2: u8 = 0x95;
/// Header length: the two bytes above and the type.
const HEADER_LEN: usize = 3;
/// The type of FMT records.
const FMT_TYPE: u8 = 0x80;
/// Length of an FMT record (`struct log_Format`): header, u8, u8, char[4], char[16],
/// char[64].
const FMT_LEN: usize = 89;
/// PX4 ULog file magic ("ULog" 0x01 0x12 0x35).
const ULOG_MAGIC: &[u8] = b"ULog\x01\x12\x35";
/// `EV` ids of AP_Logger's `LogEvent`.
const EV_ARMED: i64 = 10;
/// See [`EV_ARMED`].
const EV_DISARMED: i64 = 11;
/// Largest specific force accepted per axis, m/s² (≈ 100 g; IMUs clip near 16 g).
const MAX_ACCEL_M_S2: f64 = 1000.0;
/// Largest |altitude| accepted from a GNSS fix or an origin, m.
const MAX_ALT_M: f64 = 100_000.0;
/// Largest ground speed accepted, m/s.
const MAX_SPEED_M_S: f64 = 1000.0;
/// Static pressure range accepted, Pa.
const PRESSURE_RANGE_PA: (f64, f64) = (1_000.0, 130_000.0);
/// A forward step in a channel's time larger than this is checked against the next
/// record: a lone jump (the next record is earlier again) is a corrupt time.
const TIME_JUMP_CHECK_US: u64 = 1_000_000;

/// Why a byte sequence could not be read as a DataFlash log.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DataFlashError {
    /// No FMT record anywhere, and the data does not start with a record header.
    #[error("not an ArduPilot DataFlash log: {seen} (first bytes: {head})")]
    NotDataFlash {
        /// What the first bytes look like.
        seen: Seen,
        /// The first bytes (up to 8) in hex.
        head: String,
    },
    /// The data starts with a record header but holds no readable FMT record.
    #[error("DataFlash record header (0xA3 0x95) but no readable FMT record in {len} bytes")]
    NoFmt {
        /// Input length, bytes.
        len: usize,
    },
    /// FMT records but not one IMU record (of any instance).
    #[error("no IMU records in the DataFlash log ({records} records read)")]
    NoImu {
        /// Records read (all types).
        records: u64,
    },
}

/// What the first bytes of an input that is not a DataFlash log look like.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seen {
    /// No bytes at all.
    Empty,
    /// A PX4 ULog header (`ULog` 0x01 0x12 0x35).
    ULog,
    /// Printable text.
    Text,
    /// Other binary data.
    Binary,
}

impl fmt::Display for Seen {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Empty => "the input is empty",
            Self::ULog => "a PX4 ULog header (\"ULog\" 01 12 35)",
            Self::Text => "text",
            Self::Binary => "binary data without FMT records",
        })
    }
}

/// The input starts like a DataFlash log: a record header of type FMT whose payload
/// is a plausible format definition (name in ASCII, length at least the header,
/// known format characters).
#[must_use]
pub fn looks_like(bytes: &[u8]) -> bool {
    bytes.get(..HEADER_LEN) == Some(&[HEAD1, HEAD2, FMT_TYPE][..])
        && bytes
            .get(..FMT_LEN)
            .is_some_and(|rec| parse_fmt(rec).is_some())
}

/// Read a DataFlash log.
///
/// Damage inside the log (garbage, flipped bytes, a cut end) is passed over and
/// counted in [`ImportedLog::counts`]; the log is refused only when it is not a
/// DataFlash log at all or has no IMU record.
///
/// # Errors
///
/// [`DataFlashError::NotDataFlash`] (saying what the first bytes look like) or
/// [`DataFlashError::NoFmt`] when no FMT record can be read, and
/// [`DataFlashError::NoImu`] when the log holds no IMU record.
pub fn read(bytes: &[u8]) -> Result<ImportedLog, DataFlashError> {
    let mut parser = Parser::new();
    parser.scan(bytes);
    parser.finish(bytes)
}

#[cfg(test)]
mod tests;
