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

// ---------------------------------------------------------------------------------
// Formats and layouts

/// The C basic types of the format guide.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Basic {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
    Bool,
    Char,
}

impl Basic {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "int8_t" => Self::I8,
            "uint8_t" => Self::U8,
            "int16_t" => Self::I16,
            "uint16_t" => Self::U16,
            "int32_t" => Self::I32,
            "uint32_t" => Self::U32,
            "int64_t" => Self::I64,
            "uint64_t" => Self::U64,
            "float" => Self::F32,
            "double" => Self::F64,
            "bool" => Self::Bool,
            "char" => Self::Char,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 | Self::Bool | Self::Char => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::I64 | Self::U64 | Self::F64 => 8,
        }
    }
}

/// A field's type as an `F` message names it.
#[derive(Debug, Clone, PartialEq, Eq)]
enum FieldType {
    Basic(Basic),
    Nested(String),
}

/// One field of an `F` definition.
#[derive(Debug, Clone, PartialEq, Eq)]
struct FieldDef {
    ty: FieldType,
    /// Array length (1 for a scalar).
    count: usize,
    name: String,
}

/// Parses `name:type field;type[n] field;…`.
fn parse_format(text: &str) -> Option<(String, Vec<FieldDef>)> {
    let (name, rest) = text.split_once(':')?;
    if name.is_empty() || name.contains(char::is_whitespace) {
        return None;
    }
    let mut fields = Vec::new();
    for item in rest.split(';').filter(|s| !s.is_empty()) {
        fields.push(parse_field(item)?);
    }
    if fields.is_empty() {
        return None;
    }
    Some((name.to_owned(), fields))
}

/// Parses `type name` or `type[n] name`.
fn parse_field(item: &str) -> Option<FieldDef> {
    let (ty, name) = item.split_once(' ')?;
    let name = name.trim();
    if name.is_empty() || name.contains(char::is_whitespace) {
        return None;
    }
    let (ty, count) = match ty.split_once('[') {
        Some((base, n)) => (base, n.strip_suffix(']')?.parse::<usize>().ok()?),
        None => (ty, 1),
    };
    if ty.is_empty() || count == 0 || count > usize::from(u16::MAX) {
        return None;
    }
    let ty = match Basic::parse(ty) {
        Some(b) => FieldType::Basic(b),
        None => FieldType::Nested(ty.to_owned()),
    };
    Some(FieldDef {
        ty,
        count,
        name: name.to_owned(),
    })
}

/// Where a basic-typed top-level field lies in a topic's bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct FieldRef {
    offset: usize,
    ty: Basic,
    count: usize,
}

/// A topic's top-level fields with their offsets (nested fields have none: no channel
/// reads inside a nested type, but their size places the fields after them).
#[derive(Debug, Clone, PartialEq)]
struct Layout {
    fields: Vec<(String, Option<FieldRef>)>,
    /// Bytes with every field, trailing padding included.
    size_full: usize,
    /// Bytes without the trailing `_padding` fields (what PX4 writes).
    size_min: usize,
}

impl Layout {
    fn get(&self, name: &str) -> Option<FieldRef> {
        self.fields
            .iter()
            .find(|(n, _)| n == name)
            .and_then(|(_, f)| *f)
    }

    /// A field holding at least `count` elements.
    fn get_n(&self, name: &str, count: usize) -> Option<FieldRef> {
        self.get(name).filter(|f| f.count >= count)
    }
}

/// The byte size of a named (nested) format, memoised; `None` when it is undefined,
/// circular, deeper than [`MAX_NESTING`] or larger than a message can be.
fn named_size(
    formats: &HashMap<String, Vec<FieldDef>>,
    sizes: &mut HashMap<String, Option<usize>>,
    name: &str,
    depth: u32,
) -> Option<usize> {
    if let Some(size) = sizes.get(name) {
        return *size;
    }
    if depth > MAX_NESTING {
        return None;
    }
    let mut total = 0usize;
    let mut ok = true;
    for field in formats.get(name)? {
        let elem = match &field.ty {
            FieldType::Basic(b) => Some(b.size()),
            FieldType::Nested(n) => named_size(formats, sizes, n, depth + 1),
        };
        match elem
            .and_then(|e| e.checked_mul(field.count))
            .and_then(|s| total.checked_add(s))
        {
            Some(t) if t <= usize::from(u16::MAX) => total = t,
            _ => {
                ok = false;
                break;
            }
        }
    }
    let size = ok.then_some(total);
    sizes.insert(name.to_owned(), size);
    size
}

// ---------------------------------------------------------------------------------
// Little-endian field access (every read bounds-checked)

fn bytes_at<const N: usize>(data: &[u8], at: usize) -> Option<[u8; N]> {
    let end = at.checked_add(N)?;
    data.get(at..end)?.try_into().ok()
}

fn u16_at(data: &[u8], at: usize) -> Option<u16> {
    bytes_at::<2>(data, at).map(u16::from_le_bytes)
}

fn u32_at(data: &[u8], at: usize) -> Option<u32> {
    bytes_at::<4>(data, at).map(u32::from_le_bytes)
}

fn u64_at(data: &[u8], at: usize) -> Option<u64> {
    bytes_at::<8>(data, at).map(u64::from_le_bytes)
}

/// Element `i` of `f` as a number (any basic type but char).
fn num(data: &[u8], f: FieldRef, i: usize) -> Option<f64> {
    if i >= f.count {
        return None;
    }
    let at = f.offset.checked_add(i.checked_mul(f.ty.size())?)?;
    Some(match f.ty {
        Basic::F32 => f64::from(f32::from_le_bytes(bytes_at(data, at)?)),
        Basic::F64 => f64::from_le_bytes(bytes_at(data, at)?),
        // Integers: through i64 / u64; the precision lost above 2^53 does not matter
        // for the fields read as numbers (fix types, counts, scaled positions).
        _ => int(data, f, i)? as f64,
    })
}

/// Element `i` of an integer or bool field.
fn int(data: &[u8], f: FieldRef, i: usize) -> Option<i64> {
    if i >= f.count {
        return None;
    }
    let at = f.offset.checked_add(i.checked_mul(f.ty.size())?)?;
    Some(match f.ty {
        Basic::I8 => i64::from(i8::from_le_bytes(bytes_at(data, at)?)),
        Basic::U8 | Basic::Bool | Basic::Char => i64::from(u8::from_le_bytes(bytes_at(data, at)?)),
        Basic::I16 => i64::from(i16::from_le_bytes(bytes_at(data, at)?)),
        Basic::U16 => i64::from(u16::from_le_bytes(bytes_at(data, at)?)),
        Basic::I32 => i64::from(i32::from_le_bytes(bytes_at(data, at)?)),
        Basic::U32 => i64::from(u32::from_le_bytes(bytes_at(data, at)?)),
        Basic::I64 => i64::from_le_bytes(bytes_at(data, at)?),
        Basic::U64 => i64::try_from(u64::from_le_bytes(bytes_at(data, at)?)).ok()?,
        Basic::F32 | Basic::F64 => return None,
    })
}

// ---------------------------------------------------------------------------------
// Topics and their decoders

/// The topics read into the vocabulary (or the origin, modes and arming).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
enum Topic {
    Imu,
    VehicleGps,
    SensorGps,
    Attitude,
    Baro,
    Status,
    LocalPosition,
    Home,
    GlobalPosition,
    Other,
}

impl Topic {
    fn from_name(name: &str) -> Self {
        match name {
            "sensor_combined" => Self::Imu,
            "vehicle_gps_position" => Self::VehicleGps,
            "sensor_gps" => Self::SensorGps,
            "vehicle_attitude" => Self::Attitude,
            "vehicle_air_data" => Self::Baro,
            "vehicle_status" => Self::Status,
            "vehicle_local_position" => Self::LocalPosition,
            "home_position" => Self::Home,
            "vehicle_global_position" => Self::GlobalPosition,
            _ => Self::Other,
        }
    }

    /// The ULog topic name (the `records` key of a topic that is not a channel).
    fn ulog_name(self) -> &'static str {
        match self {
            Self::Imu => "sensor_combined",
            Self::VehicleGps => "vehicle_gps_position",
            Self::SensorGps => "sensor_gps",
            Self::Attitude => "vehicle_attitude",
            Self::Baro => "vehicle_air_data",
            Self::Status => "vehicle_status",
            Self::LocalPosition => "vehicle_local_position",
            Self::Home => "home_position",
            Self::GlobalPosition => "vehicle_global_position",
            Self::Other => "other",
        }
    }
}

/// A number field and the factor to SI units.
#[derive(Debug, Clone, Copy)]
struct Scaled {
    field: FieldRef,
    scale: f64,
}

impl Scaled {
    fn read(self, data: &[u8]) -> Option<f64> {
        num(data, self.field, 0).map(|v| v * self.scale)
    }
}

/// The first of `candidates` (field name, scale) that the layout has.
fn scaled(layout: &Layout, candidates: &[(&str, f64)]) -> Option<Scaled> {
    candidates.iter().find_map(|(name, scale)| {
        layout.get(name).map(|field| Scaled {
            field,
            scale: *scale,
        })
    })
}

#[derive(Debug, Clone, Copy)]
struct ImuFields {
    accel: FieldRef,
    accel_relative: Option<FieldRef>,
}

#[derive(Debug, Clone, Copy)]
struct GpsFields {
    lat_deg: Scaled,
    lon_deg: Scaled,
    alt_msl_m: Scaled,
    alt_ellipsoid_m: Option<Scaled>,
    fix_type: FieldRef,
    eph_m: Option<FieldRef>,
    epv_m: Option<FieldRef>,
    hdop: Option<FieldRef>,
    vdop: Option<FieldRef>,
    vel_m_s: Option<FieldRef>,
    cog_rad: Option<FieldRef>,
    s_acc_m_s: Option<FieldRef>,
    heading_acc_rad: Option<FieldRef>,
    satellites_used: Option<FieldRef>,
}

#[derive(Debug, Clone, Copy)]
struct StatusFields {
    nav_state: Option<FieldRef>,
    arming_state: Option<FieldRef>,
}

#[derive(Debug, Clone, Copy)]
struct LocalPositionFields {
    xy_global: FieldRef,
    ref_lat: FieldRef,
    ref_lon: FieldRef,
    ref_alt: FieldRef,
    /// `vx`, `vy`, `vz` (m/s, NED).
    vel: Option<[FieldRef; 3]>,
    /// `heading` (older PX4: `yaw`), rad.
    heading: Option<FieldRef>,
}

#[derive(Debug, Clone, Copy)]
struct GlobalFields {
    lat: FieldRef,
    lon: FieldRef,
    alt: FieldRef,
    /// `vel_n`, `vel_e`, `vel_d` (older PX4), m/s.
    vel: Option<[FieldRef; 3]>,
    /// `yaw` (older PX4), rad.
    yaw: Option<FieldRef>,
}

/// A `vehicle_global_position` record, read: time (µs), lat, lon (deg), alt (m
/// AMSL), its own velocity (m/s NED) and heading (rad) when the topic has them.
type GlobalRaw = (u64, [f64; 3], Option<[f64; 3]>, Option<f64>);
/// A `vehicle_local_position` sample: time (µs), velocity (m/s NED), heading (rad).
type LocalRaw = (u64, Option<[f64; 3]>, Option<f64>);

#[derive(Debug, Clone, Copy)]
struct HomeFields {
    lat: FieldRef,
    lon: FieldRef,
    alt: FieldRef,
    valid_hpos: Option<FieldRef>,
    valid_alt: Option<FieldRef>,
}

/// How a topic's bytes become a record.
#[derive(Debug, Clone)]
enum Decoder {
    Imu(ImuFields),
    Gps(Box<GpsFields>),
    Attitude { q: FieldRef },
    Baro { pressure_pa: FieldRef },
    Status(StatusFields),
    LocalPosition(Box<LocalPositionFields>),
    Home(HomeFields),
    GlobalPosition(Box<GlobalFields>),
}

impl Decoder {
    /// The decoder for `topic` when its layout has the fields it needs.
    fn build(topic: Topic, l: &Layout) -> Option<Self> {
        Some(match topic {
            Topic::Imu => Self::Imu(ImuFields {
                accel: l.get_n("accelerometer_m_s2", 3)?,
                accel_relative: l.get("accelerometer_timestamp_relative"),
            }),
            Topic::VehicleGps | Topic::SensorGps => Self::Gps(Box::new(GpsFields {
                lat_deg: scaled(l, &[("latitude_deg", 1.0), ("lat", 1e-7)])?,
                lon_deg: scaled(l, &[("longitude_deg", 1.0), ("lon", 1e-7)])?,
                alt_msl_m: scaled(l, &[("altitude_msl_m", 1.0), ("alt", 1e-3)])?,
                alt_ellipsoid_m: scaled(
                    l,
                    &[("altitude_ellipsoid_m", 1.0), ("alt_ellipsoid", 1e-3)],
                ),
                fix_type: l.get("fix_type")?,
                eph_m: l.get("eph"),
                epv_m: l.get("epv"),
                hdop: l.get("hdop"),
                vdop: l.get("vdop"),
                vel_m_s: l.get("vel_m_s"),
                cog_rad: l.get("cog_rad"),
                s_acc_m_s: l.get("s_variance_m_s"),
                heading_acc_rad: l.get("heading_accuracy"),
                satellites_used: l.get("satellites_used"),
            })),
            Topic::Attitude => Self::Attitude {
                q: l.get_n("q", 4)?,
            },
            Topic::Baro => Self::Baro {
                pressure_pa: l.get("baro_pressure_pa")?,
            },
            Topic::Status => {
                let fields = StatusFields {
                    nav_state: l.get("nav_state"),
                    arming_state: l.get("arming_state"),
                };
                if fields.nav_state.is_none() && fields.arming_state.is_none() {
                    return None;
                }
                Self::Status(fields)
            }
            Topic::LocalPosition => Self::LocalPosition(Box::new(LocalPositionFields {
                xy_global: l.get("xy_global")?,
                ref_lat: l.get("ref_lat")?,
                ref_lon: l.get("ref_lon")?,
                ref_alt: l.get("ref_alt")?,
                vel: l
                    .get("vx")
                    .zip(l.get("vy"))
                    .zip(l.get("vz"))
                    .map(|((x, y), z)| [x, y, z]),
                heading: l.get("heading").or_else(|| l.get("yaw")),
            })),
            Topic::GlobalPosition => Self::GlobalPosition(Box::new(GlobalFields {
                lat: l.get("lat")?,
                lon: l.get("lon")?,
                alt: l.get("alt")?,
                vel: l
                    .get("vel_n")
                    .zip(l.get("vel_e"))
                    .zip(l.get("vel_d"))
                    .map(|((n, e), d)| [n, e, d]),
                yaw: l.get("yaw"),
            })),
            Topic::Home => Self::Home(HomeFields {
                lat: l.get("lat")?,
                lon: l.get("lon")?,
                alt: l.get("alt")?,
                valid_hpos: l.get("valid_hpos"),
                valid_alt: l.get("valid_alt"),
            }),
            Topic::Other => return None,
        })
    }
}

/// A topic's `timestamp`, unwrapped when narrower than 64 bits (the guide asks readers
/// to handle the wrap-around of u32 / u16 / u8 stamps).
#[derive(Debug, Clone, Copy)]
struct Clock {
    field: FieldRef,
    /// 1 for µs, 1000 for the u8 stamp (ms).
    unit_us: u64,
    bits: u32,
    last_raw: Option<u64>,
    wraps: u64,
}

impl Clock {
    fn new(field: FieldRef) -> Option<Self> {
        let (bits, unit_us) = match field.ty {
            Basic::U64 => (64, 1),
            Basic::U32 => (32, 1),
            Basic::U16 => (16, 1),
            Basic::U8 => (8, 1000),
            _ => return None,
        };
        Some(Self {
            field,
            unit_us,
            bits,
            last_raw: None,
            wraps: 0,
        })
    }

    fn time_us(&mut self, data: &[u8]) -> Option<u64> {
        let at = self.field.offset;
        let raw = match self.field.ty {
            Basic::U64 => u64_at(data, at)?,
            Basic::U32 => u64::from(u32_at(data, at)?),
            Basic::U16 => u64::from(u16_at(data, at)?),
            _ => u64::from(*data.get(at)?),
        };
        if self.bits >= 64 {
            return Some(raw);
        }
        if self.last_raw.is_some_and(|last| raw < last) {
            self.wraps = self.wraps.saturating_add(1);
        }
        self.last_raw = Some(raw);
        let span = 1u64.checked_shl(self.bits)?;
        self.wraps
            .checked_mul(span)?
            .checked_add(raw)?
            .checked_mul(self.unit_us)
    }
}

/// One `A` subscription.
#[derive(Debug, Clone)]
struct Subscription {
    topic: Topic,
    multi_id: u8,
    size_min: usize,
    size_full: usize,
    clock: Option<Clock>,
    decoder: Option<Decoder>,
}

// ---------------------------------------------------------------------------------
// The walk over messages

/// Why a message was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reject {
    /// Bad size or content (`bad_records`).
    Bad,
    /// Unknown `msg_type` or `msg_id` (`unknown_type`).
    Unknown,
}

/// What a header at some offset looks like, for skipping and resyncing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Probe {
    /// Not a message header.
    Implausible,
    /// The stretch ends here, or fewer bytes than a header remain.
    End,
    /// A plausible header whose message runs past the stretch.
    Cut,
    /// A plausible message ending at this offset.
    Next(usize),
}

/// What undoes an applied definition or subscription.
#[derive(Debug)]
enum Undo {
    Format {
        name: String,
        previous: Option<Vec<FieldDef>>,
    },
    Subscription {
        id: u16,
        previous: Option<Subscription>,
        was_dead: bool,
    },
}

/// How a stretch of messages ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Walk {
    /// At the stretch's end exactly.
    End,
    /// A message starting at this offset runs past the stretch's end.
    Cut(usize),
}

/// The records read so far.
#[derive(Debug, Default)]
struct Sink {
    counts: ImportCounts,
    /// Records per topic and instance (all records whose size was right).
    per_topic: BTreeMap<Topic, BTreeMap<u8, u64>>,
    imu: Vec<ImuRecord>,
    gnss_vehicle: Vec<GpsRaw>,
    gnss_sensor: Vec<GpsRaw>,
    attitude: Vec<AttitudeRecord>,
    baro: Vec<BaroRecord>,
    /// (time, nav_state, arming_state) of the primary vehicle_status.
    status: Vec<(u64, Option<u8>, Option<u8>)>,
    origin_local: Option<LogOrigin>,
    origin_home: Option<LogOrigin>,
    global: Vec<GlobalRaw>,
    local: Vec<LocalRaw>,
    sys_name: Option<String>,
    ver_sw: Option<String>,
    ver_sw_release: Option<u32>,
    dropouts: u64,
    dropout_ms: u64,
    logged_strings: u64,
}

struct Reader<'a> {
    bytes: &'a [u8],
    formats: HashMap<String, Vec<FieldDef>>,
    sizes: HashMap<String, Option<usize>>,
    subs: HashMap<u16, Subscription>,
    /// `msg_id`s whose subscription could not be used (unresolvable format, removed):
    /// their data messages are counted bad, not unknown.
    dead_ids: HashSet<u16>,
    /// Starts of the appended-data stretches, increasing, inside the file.
    appended: Vec<usize>,
    sink: Sink,
}

impl<'a> Reader<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Self {
            bytes,
            formats: HashMap::new(),
            sizes: HashMap::new(),
            subs: HashMap::new(),
            dead_ids: HashSet::new(),
            appended: Vec::new(),
            sink: Sink::default(),
        }
    }

    /// Reads the flag bits, then each stretch of messages: the log, then every
    /// appended stretch (a message cut by a stretch's end is dropped, its bytes
    /// counted skipped; a message cut by the file's end sets `truncated`).
    fn run(&mut self) -> Result<(), ULogError> {
        let len = self.bytes.len();
        let mut pos = self.read_flag_bits()?;
        let mut ends = self.appended.clone();
        ends.push(len);
        for limit in ends {
            if let Walk::Cut(at) = self.walk(pos, limit) {
                if limit == len {
                    self.sink.counts.truncated = true;
                } else {
                    self.skip(limit.saturating_sub(at));
                }
            }
            pos = limit;
        }
        Ok(())
    }

    fn skip(&mut self, n: usize) {
        self.sink.counts.skipped_bytes = self
            .sink
            .counts
            .skipped_bytes
            .saturating_add(u64::try_from(n).unwrap_or(u64::MAX));
    }

    /// The `B` message at offset 16, if there: refuses unknown incompatible bits and
    /// records the appended-data offsets. Returns where the next message starts.
    fn read_flag_bits(&mut self) -> Result<usize, ULogError> {
        let start = FILE_HEADER_LEN;
        let Some((size, typ)) = self.header(start) else {
            return Ok(start);
        };
        let end = start + MSG_HEADER_LEN + size;
        let payload = self.bytes.get(start + MSG_HEADER_LEN..end);
        let Some(payload) = payload.filter(|_| typ == b'B' && size >= FLAG_BITS_LEN) else {
            // No flag bits (logs before they existed), or damaged ones: the walk
            // judges the message like any other.
            return Ok(start);
        };
        let incompat = payload.get(8..16).unwrap_or_default();
        let mut unknown = Vec::new();
        for (byte, &bits) in (0u8..).zip(incompat) {
            let known = if byte == 0 {
                INCOMPAT0_DATA_APPENDED
            } else {
                0
            };
            for bit in 0..8u8 {
                if bits & !known & (1 << bit) != 0 {
                    unknown.push(FlagBit { byte, bit });
                }
            }
        }
        if !unknown.is_empty() {
            return Err(ULogError::IncompatibleFlags { unknown });
        }
        let appended = incompat
            .first()
            .is_some_and(|b| b & INCOMPAT0_DATA_APPENDED != 0);
        if appended {
            let mut last = end;
            for i in 0..3 {
                let Some(offset) = u64_at(payload, 16 + 8 * i) else {
                    continue;
                };
                if offset == 0 {
                    continue;
                }
                match usize::try_from(offset) {
                    // Data appended beyond the end of a cut copy: nothing to read there.
                    Ok(o) if o > last && o >= self.bytes.len() => {}
                    Ok(o) if o > last => {
                        self.appended.push(o);
                        last = o;
                    }
                    _ => self.sink.counts.bad_records += 1,
                }
            }
        }
        Ok(end)
    }

    /// `(msg_size, msg_type)` at `pos`.
    fn header(&self, pos: usize) -> Option<(usize, u8)> {
        let size = u16_at(self.bytes, pos)?;
        let typ = *self.bytes.get(pos.checked_add(2)?)?;
        Some((usize::from(size), typ))
    }

    /// Reads messages from `pos` to `limit`.
    fn walk(&mut self, mut pos: usize, limit: usize) -> Walk {
        loop {
            if pos >= limit {
                return Walk::End;
            }
            let header = self.header(pos).filter(|_| pos + MSG_HEADER_LEN <= limit);
            let Some((size, typ)) = header else {
                return Walk::Cut(pos);
            };
            let end = pos + MSG_HEADER_LEN + size;
            if end > limit {
                if self.probe(pos, limit) == Probe::Cut {
                    return Walk::Cut(pos);
                }
                self.sink.counts.bad_records += 1;
                pos = self.resync(pos, limit);
                continue;
            }
            let payload = self
                .bytes
                .get(pos + MSG_HEADER_LEN..end)
                .unwrap_or_default();
            match self.judge(typ, payload, end, limit) {
                Ok(()) => pos = end,
                Err(reject) => {
                    match reject {
                        Reject::Bad => self.sink.counts.bad_records += 1,
                        Reject::Unknown => self.sink.counts.unknown_type += 1,
                    }
                    pos = if self.probe(end, limit) == Probe::Implausible {
                        self.resync(pos, limit)
                    } else {
                        end
                    };
                }
            }
        }
    }

    /// Applies one complete message. A message whose size is fixed or checked against
    /// its format stands on its own; a variable-size one is believed only when a
    /// plausible header follows it. A definition or a subscription may be what makes
    /// the next header plausible, so it is applied first and undone if none follows.
    fn judge(&mut self, typ: u8, payload: &[u8], end: usize, limit: usize) -> Result<(), Reject> {
        match typ {
            _ if !is_known_type(typ) => Err(Reject::Unknown),
            b'D' | b'S' | b'O' | b'R' => self.handle(typ, payload),
            b'F' | b'A' => {
                let undo = if typ == b'F' {
                    self.on_format(payload)?
                } else {
                    self.on_add_logged(payload)?
                };
                if self.probe(end, limit) == Probe::Implausible {
                    self.undo(undo);
                    Err(Reject::Bad)
                } else {
                    Ok(())
                }
            }
            _ if self.probe(end, limit) == Probe::Implausible => Err(Reject::Bad),
            _ => self.handle(typ, payload),
        }
    }

    fn undo(&mut self, undo: Undo) {
        match undo {
            Undo::Format { name, previous } => {
                match previous {
                    Some(fields) => self.formats.insert(name, fields),
                    None => self.formats.remove(&name),
                };
                self.sizes.clear();
            }
            Undo::Subscription {
                id,
                previous,
                was_dead,
            } => {
                match previous {
                    Some(sub) => self.subs.insert(id, sub),
                    None => self.subs.remove(&id),
                };
                if was_dead {
                    self.dead_ids.insert(id);
                }
            }
        }
    }

    /// The next offset after `from` where reading can resume: just past a sync magic,
    /// or at the first of [`RESYNC_CHAIN`] plausible messages in a row; `limit` when
    /// there is none. The bytes passed are counted skipped.
    fn resync(&mut self, from: usize, limit: usize) -> usize {
        let mut q = from + 1;
        while q + MSG_HEADER_LEN <= limit {
            let to = q + SYNC_MAGIC.len();
            if to <= limit && self.bytes.get(q..to) == Some(&SYNC_MAGIC[..]) {
                self.skip(to - from);
                return to;
            }
            if self.chain_holds(q, limit, RESYNC_CHAIN) {
                self.skip(q - from);
                return q;
            }
            q += 1;
        }
        self.skip(limit.saturating_sub(from));
        limit
    }

    /// `n` plausible messages follow one another from `q` (fewer when the stretch
    /// ends first).
    fn chain_holds(&self, mut q: usize, limit: usize, n: usize) -> bool {
        for i in 0..n {
            match self.probe(q, limit) {
                Probe::Next(next) => q = next,
                Probe::End if i > 0 => return true,
                _ => return false,
            }
        }
        true
    }

    /// Whether a message header at `q` is plausible (type known, size fitting the type,
    /// content consistent where cheap to check).
    fn probe(&self, q: usize, limit: usize) -> Probe {
        if q >= limit || q + MSG_HEADER_LEN > limit {
            return Probe::End;
        }
        let Some((size, typ)) = self.header(q) else {
            return Probe::End;
        };
        let min = match typ {
            b'F' => 4,
            b'I' | b'P' => 3,
            b'M' | b'Q' => 4,
            b'A' => 4,
            b'D' => 2,
            b'L' => 9,
            b'C' => 11,
            b'S' => SYNC_MAGIC.len(),
            b'O' | b'R' => 2,
            b'B' if q == FILE_HEADER_LEN => FLAG_BITS_LEN,
            _ => return Probe::Implausible,
        };
        if size < min || (matches!(typ, b'O' | b'R') && size != 2) {
            return Probe::Implausible;
        }
        let start = q + MSG_HEADER_LEN;
        let end = start + size;
        let available = self.bytes.get(start..end.min(limit)).unwrap_or_default();
        let plausible = match typ {
            b'D' => u16_at(available, 0).is_none_or(|id| self.data_size_fits(id, size - 2)),
            _ if end > limit => true,
            b'F' => looks_like_format(available),
            b'I' => key_fits(available),
            // Parameters are int32_t or float.
            b'P' => key_value(available).is_ok_and(|(_, _, value)| value.len() == 4),
            b'M' => {
                available.first().is_some_and(|c| *c <= 1)
                    && key_fits(available.get(1..).unwrap_or_default())
            }
            b'Q' => key_fits(available.get(1..).unwrap_or_default()),
            b'A' => available
                .get(3..)
                .filter(|name| name.len() <= MAX_NAME_LEN)
                .and_then(|name| std::str::from_utf8(name).ok())
                .is_some_and(|name| self.formats.contains_key(name)),
            b'L' => is_log_text(available, 9),
            b'C' => is_log_text(available, 11),
            b'S' => available.starts_with(&SYNC_MAGIC),
            _ => true,
        };
        match (plausible, end > limit) {
            (false, _) => Probe::Implausible,
            (true, true) => Probe::Cut,
            (true, false) => Probe::Next(end),
        }
    }

    /// A data message of `len` bytes fits subscription `id` (any size for a dead id).
    fn data_size_fits(&self, id: u16, len: usize) -> bool {
        match self.subs.get(&id) {
            Some(sub) => (sub.size_min..=sub.size_full).contains(&len),
            None => self.dead_ids.contains(&id),
        }
    }

    fn handle(&mut self, typ: u8, payload: &[u8]) -> Result<(), Reject> {
        match typ {
            b'D' => self.on_data(payload),
            b'R' => {
                let id = u16_at(payload, 0).ok_or(Reject::Bad)?;
                if self.subs.remove(&id).is_some() {
                    self.dead_ids.insert(id);
                }
                Ok(())
            }
            b'I' => self.on_info(payload),
            b'M' => key_value(payload.get(1..).unwrap_or_default()).map(|_| ()),
            b'P' => key_value(payload).map(|_| ()),
            b'Q' => key_value(payload.get(1..).unwrap_or_default()).map(|_| ()),
            b'L' | b'C' => {
                self.sink.logged_strings += 1;
                Ok(())
            }
            b'S' => {
                if payload.starts_with(&SYNC_MAGIC) {
                    Ok(())
                } else {
                    Err(Reject::Bad)
                }
            }
            b'O' => {
                let ms = u16_at(payload, 0).ok_or(Reject::Bad)?;
                self.sink.dropouts += 1;
                self.sink.dropout_ms += u64::from(ms);
                Ok(())
            }
            // Flag bits anywhere but first are not a valid log.
            b'B' => Err(Reject::Bad),
            _ => Err(Reject::Unknown),
        }
    }

    fn on_format(&mut self, payload: &[u8]) -> Result<Undo, Reject> {
        let text = std::str::from_utf8(payload).map_err(|_| Reject::Bad)?;
        let (name, fields) = parse_format(text).ok_or(Reject::Bad)?;
        let previous = self.formats.insert(name.clone(), fields);
        // A redefinition changes every size computed so far.
        self.sizes.clear();
        Ok(Undo::Format { name, previous })
    }

    fn layout(&mut self, name: &str) -> Option<Layout> {
        let defs = self.formats.get(name)?;
        let mut fields = Vec::with_capacity(defs.len());
        let mut offset = 0usize;
        let mut size_min = 0usize;
        for def in defs {
            let (elem, field_ref) = match &def.ty {
                FieldType::Basic(b) => (b.size(), Some(*b)),
                FieldType::Nested(n) => (named_size(&self.formats, &mut self.sizes, n, 1)?, None),
            };
            let size = elem.checked_mul(def.count)?;
            fields.push((
                def.name.clone(),
                field_ref.map(|ty| FieldRef {
                    offset,
                    ty,
                    count: def.count,
                }),
            ));
            offset = offset.checked_add(size)?;
            if !def.name.starts_with("_padding") {
                size_min = offset;
            }
        }
        (offset <= usize::from(u16::MAX)).then_some(Layout {
            fields,
            size_full: offset,
            size_min,
        })
    }

    fn on_add_logged(&mut self, payload: &[u8]) -> Result<Undo, Reject> {
        let multi_id = *payload.first().ok_or(Reject::Bad)?;
        let id = u16_at(payload, 1).ok_or(Reject::Bad)?;
        let name =
            std::str::from_utf8(payload.get(3..).unwrap_or_default()).map_err(|_| Reject::Bad)?;
        let Some(layout) = self.layout(name) else {
            self.subs.remove(&id);
            self.dead_ids.insert(id);
            return Err(Reject::Bad);
        };
        let topic = Topic::from_name(name);
        let sub = Subscription {
            topic,
            multi_id,
            size_min: layout.size_min,
            size_full: layout.size_full,
            clock: layout.get("timestamp").and_then(Clock::new),
            decoder: Decoder::build(topic, &layout),
        };
        let was_dead = self.dead_ids.remove(&id);
        let previous = self.subs.insert(id, sub);
        Ok(Undo::Subscription {
            id,
            previous,
            was_dead,
        })
    }

    fn on_info(&mut self, payload: &[u8]) -> Result<(), Reject> {
        let (ty, key, value) = key_value(payload)?;
        let text = || {
            ty.starts_with("char[").then(|| {
                String::from_utf8_lossy(value)
                    .trim_matches(char::from(0))
                    .trim()
                    .to_owned()
            })
        };
        match key {
            "sys_name" => self.sink.sys_name = text(),
            "ver_sw" => self.sink.ver_sw = text(),
            "ver_sw_release" if ty == "uint32_t" => self.sink.ver_sw_release = u32_at(value, 0),
            _ => {}
        }
        Ok(())
    }

    fn on_data(&mut self, payload: &[u8]) -> Result<(), Reject> {
        let id = u16_at(payload, 0).ok_or(Reject::Bad)?;
        let data = payload.get(2..).unwrap_or_default();
        let Some(sub) = self.subs.get_mut(&id) else {
            return Err(if self.dead_ids.contains(&id) {
                Reject::Bad
            } else {
                Reject::Unknown
            });
        };
        if !(sub.size_min..=sub.size_full).contains(&data.len()) {
            return Err(Reject::Bad);
        }
        self.sink.record(sub, data);
        Ok(())
    }

    fn finish(self) -> ImportedLog {
        self.sink.finish()
    }
}

/// `key_len`, then a `"type name"` key that fits the payload: the I / P shape.
fn key_fits(payload: &[u8]) -> bool {
    key_value(payload).is_ok()
}

/// Splits an info / parameter payload into (type, name, value bytes).
fn key_value(payload: &[u8]) -> Result<(&str, &str, &[u8]), Reject> {
    let key_len = usize::from(*payload.first().ok_or(Reject::Bad)?);
    let key = payload.get(1..1 + key_len).ok_or(Reject::Bad)?;
    if !key.iter().all(|c| c.is_ascii_graphic() || *c == b' ') {
        return Err(Reject::Bad);
    }
    let key = std::str::from_utf8(key).map_err(|_| Reject::Bad)?;
    let (ty, name) = key.split_once(' ').ok_or(Reject::Bad)?;
    if ty.is_empty() || name.is_empty() {
        return Err(Reject::Bad);
    }
    Ok((ty, name, payload.get(1 + key_len..).unwrap_or_default()))
}

/// A message type of the format guide.
fn is_known_type(typ: u8) -> bool {
    matches!(
        typ,
        b'B' | b'F' | b'I' | b'M' | b'P' | b'Q' | b'A' | b'R' | b'D' | b'L' | b'C' | b'S' | b'O'
    )
}

/// A logged string: its level ('0'–'7' as PX4 writes it, or 0–7), then text from
/// `text_at` on (its first [`PROBE_TEXT_LEN`] bytes UTF-8, a character cut at the end
/// allowed).
fn is_log_text(payload: &[u8], text_at: usize) -> bool {
    let level_ok = payload
        .first()
        .is_some_and(|&l| l <= 7 || (b'0'..=b'7').contains(&l));
    let text = payload.get(text_at..).unwrap_or_default();
    let head = text.get(..PROBE_TEXT_LEN).unwrap_or(text);
    level_ok && utf8_or_cut(head)
}

/// An `F` payload's start: a topic name of at most [`MAX_NAME_LEN`] bytes, a colon,
/// then printable ASCII (the first [`PROBE_TEXT_LEN`] bytes are looked at).
fn looks_like_format(payload: &[u8]) -> bool {
    let head = payload.get(..PROBE_TEXT_LEN).unwrap_or(payload);
    let name_ok = head
        .iter()
        .take(MAX_NAME_LEN + 1)
        .position(|&c| c == b':')
        .is_some_and(|colon| colon > 0);
    name_ok && head.iter().all(|c| c.is_ascii_graphic() || *c == b' ')
}

/// UTF-8, or invalid only because the bytes end inside a character.
fn utf8_or_cut(bytes: &[u8]) -> bool {
    match std::str::from_utf8(bytes) {
        Ok(_) => true,
        Err(e) => e.error_len().is_none(),
    }
}

// ---------------------------------------------------------------------------------
// Records

impl Sink {
    fn reject(&mut self) {
        self.counts.rejected_values += 1;
    }

    /// Counts one record of `sub` and decodes it when it is the primary instance.
    fn record(&mut self, sub: &mut Subscription, data: &[u8]) {
        let count = self
            .per_topic
            .entry(sub.topic)
            .or_default()
            .entry(sub.multi_id)
            .or_default();
        *count += 1;
        if sub.topic == Topic::Other || sub.multi_id != 0 {
            return;
        }
        let (Some(decoder), Some(clock)) = (sub.decoder.as_ref(), sub.clock.as_mut()) else {
            // A topic of ours whose format lacks the fields read from it.
            self.counts.bad_records += 1;
            return;
        };
        let Some(time_us) = clock.time_us(data).filter(|t| *t > 0) else {
            self.reject();
            return;
        };
        match decoder {
            Decoder::Imu(f) => self.decode_imu(*f, time_us, data),
            Decoder::Gps(f) => {
                if let Some(fix) = self.decode_gps(f, time_us, data) {
                    match sub.topic {
                        Topic::VehicleGps => self.gnss_vehicle.push(fix),
                        _ => self.gnss_sensor.push(fix),
                    }
                }
            }
            Decoder::Attitude { q } => self.decode_attitude(*q, time_us, data),
            Decoder::Baro { pressure_pa } => match num(data, *pressure_pa, 0) {
                Some(p) if in_range(p, PRESSURE_RANGE_PA) => {
                    self.baro.push(BaroRecord {
                        time_us,
                        pressure_hpa: p / 100.0,
                    });
                }
                _ => self.reject(),
            },
            Decoder::Status(f) => {
                let read = |field: Option<FieldRef>| {
                    field
                        .and_then(|f| int(data, f, 0))
                        .and_then(|v| u8::try_from(v).ok())
                };
                self.status
                    .push((time_us, read(f.nav_state), read(f.arming_state)));
            }
            Decoder::LocalPosition(f) => self.decode_local_position(**f, time_us, data),
            Decoder::Home(f) => self.decode_home(*f, time_us, data),
            Decoder::GlobalPosition(f) => self.decode_global(**f, time_us, data),
        }
    }

    fn decode_imu(&mut self, f: ImuFields, time_us: u64, data: &[u8]) {
        let mut accel = [0.0; 3];
        for (i, a) in accel.iter_mut().enumerate() {
            match num(data, f.accel, i) {
                Some(v) if v.is_finite() && v.abs() <= MAX_ACCEL_M_S2 => *a = v,
                _ => return self.reject(),
            }
        }
        // SensorCombined.msg: the accelerometer sample is at timestamp + relative, and
        // RELATIVE_TIMESTAMP_INVALID says the accelerometer values are invalid.
        let relative = f.accel_relative.and_then(|r| int(data, r, 0)).unwrap_or(0);
        if relative == RELATIVE_TIMESTAMP_INVALID {
            return self.reject();
        }
        let Some(time_us) = u64::try_from(i128::from(time_us) + i128::from(relative))
            .ok()
            .filter(|t| *t > 0)
        else {
            return self.reject();
        };
        self.imu.push(ImuRecord {
            source: ImuSource::FlightLog,
            time_us,
            specific_force_frd_m_s2: accel,
        });
    }

    fn decode_gps(&mut self, f: &GpsFields, time_us: u64, data: &[u8]) -> Option<GpsRaw> {
        let fix_type = match int(data, f.fix_type, 0).and_then(fix_type) {
            Some(t) => t,
            None => {
                self.reject();
                return None;
            }
        };
        let lat = f.lat_deg.read(data).filter(|v| v.abs() <= 90.0);
        let lon = f.lon_deg.read(data).filter(|v| v.abs() <= 180.0);
        let alt = f
            .alt_msl_m
            .read(data)
            .filter(|v| in_range(*v, GNSS_ALT_RANGE_M));
        let (Some(lat_deg), Some(lon_deg), Some(alt_msl_m)) = (lat, lon, alt) else {
            self.reject();
            return None;
        };
        let read = |field: Option<FieldRef>| field.and_then(|fr| num(data, fr, 0));
        let alt_ellipsoid = f.alt_ellipsoid_m.and_then(|s| s.read(data));
        let alt_ellipsoid_m = self.optional(alt_ellipsoid, GNSS_ALT_RANGE_M, false);
        let accuracy = (0.0, MAX_ACCURACY);
        let cog_deg = self
            .optional(read(f.cog_rad), (-TAU, TAU), false)
            .map(|c| c.to_degrees().rem_euclid(360.0));
        Some(GpsRaw {
            time_us,
            lat_deg,
            lon_deg,
            alt_msl_m,
            alt_ellipsoid_m,
            hdop: self.optional(read(f.hdop), accuracy, true),
            vdop: self.optional(read(f.vdop), accuracy, true),
            ground_speed_m_s: self.optional(read(f.vel_m_s), (0.0, MAX_GNSS_SPEED_M_S), false),
            course_deg: cog_deg,
            fix_type,
            satellites_visible: f
                .satellites_used
                .and_then(|s| int(data, s, 0))
                .and_then(|n| u8::try_from(n).ok()),
            h_acc_m: self.optional(read(f.eph_m), accuracy, true),
            v_acc_m: self.optional(read(f.epv_m), accuracy, true),
            vel_acc_m_s: self.optional(read(f.s_acc_m_s), accuracy, true),
            hdg_acc_deg: self
                .optional(read(f.heading_acc_rad), (0.0, TAU), true)
                .map(f64::to_degrees),
        })
    }

    /// An optional value: `None` when absent (or zero and `zero_unset`, PX4's "not
    /// known"), counted rejected and `None` when NaN, infinite or outside `range`.
    fn optional(&mut self, v: Option<f64>, range: (f64, f64), zero_unset: bool) -> Option<f64> {
        match v {
            None => None,
            Some(x) if zero_unset && x == 0.0 => None,
            Some(x) if x.is_finite() && in_range(x, range) => Some(x),
            Some(_) => {
                self.reject();
                None
            }
        }
    }

    fn decode_attitude(&mut self, f: FieldRef, time_us: u64, data: &[u8]) {
        let mut q = [0.0; 4];
        for (i, c) in q.iter_mut().enumerate() {
            match num(data, f, i) {
                Some(v) if v.is_finite() => *c = v,
                _ => return self.reject(),
            }
        }
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return self.reject();
        }
        let [w, x, y, z] = q.map(|c| c / norm);
        let (roll_rad, pitch_rad, yaw_rad) = euler_321_from_quaternion(w, x, y, z);
        self.attitude.push(AttitudeRecord {
            time_us,
            roll_rad,
            pitch_rad,
            yaw_rad,
        });
    }

    fn decode_local_position(&mut self, f: LocalPositionFields, time_us: u64, data: &[u8]) {
        let speed = (-MAX_GNSS_SPEED_M_S, MAX_GNSS_SPEED_M_S);
        let vel = f.vel.and_then(|[x, y, z]| {
            let v = [x, y, z].map(|c| num(data, c, 0));
            match v {
                [Some(x), Some(y), Some(z)] if [x, y, z].iter().all(|c| in_range(*c, speed)) => {
                    Some([x, y, z])
                }
                // NaN when the estimator has no velocity: this sample gives none.
                _ => {
                    self.reject();
                    None
                }
            }
        });
        let heading = self.optional(f.heading.and_then(|h| num(data, h, 0)), (-TAU, TAU), false);
        if vel.is_some() || heading.is_some() {
            self.local.push((time_us, vel, heading));
        }
        if self.origin_local.is_some() || int(data, f.xy_global, 0).unwrap_or(0) == 0 {
            return;
        }
        match origin(
            time_us,
            num(data, f.ref_lat, 0),
            num(data, f.ref_lon, 0),
            num(data, f.ref_alt, 0),
        ) {
            Some(o) => self.origin_local = Some(o),
            None => self.reject(),
        }
    }

    fn decode_home(&mut self, f: HomeFields, time_us: u64, data: &[u8]) {
        let flag =
            |field: Option<FieldRef>| field.is_none_or(|f| int(data, f, 0).unwrap_or(0) != 0);
        if self.origin_home.is_some() || !flag(f.valid_hpos) || !flag(f.valid_alt) {
            return;
        }
        match origin(
            time_us,
            num(data, f.lat, 0),
            num(data, f.lon, 0),
            num(data, f.alt, 0),
        ) {
            Some(o) => self.origin_home = Some(o),
            None => self.reject(),
        }
    }

    /// A `vehicle_global_position` record: NaN or out-of-range position or velocity
    /// drops it (counted); a bad `yaw` only loses the heading (counted).
    fn decode_global(&mut self, f: GlobalFields, time_us: u64, data: &[u8]) {
        let lat = num(data, f.lat, 0).filter(|v| v.abs() <= 90.0);
        let lon = num(data, f.lon, 0).filter(|v| v.abs() <= 180.0);
        let alt = num(data, f.alt, 0).filter(|v| in_range(*v, GNSS_ALT_RANGE_M));
        let (Some(lat), Some(lon), Some(alt)) = (lat, lon, alt) else {
            return self.reject();
        };
        let speed = (-MAX_GNSS_SPEED_M_S, MAX_GNSS_SPEED_M_S);
        let vel = match f.vel.map(|v| v.map(|c| num(data, c, 0))) {
            None => None,
            Some([Some(n), Some(e), Some(d)]) if [n, e, d].iter().all(|c| in_range(*c, speed)) => {
                Some([n, e, d])
            }
            Some(_) => return self.reject(),
        };
        let yaw = self.optional(f.yaw.and_then(|y| num(data, y, 0)), (-TAU, TAU), false);
        self.global.push((time_us, [lat, lon, alt], vel, yaw));
    }

    fn finish(mut self) -> ImportedLog {
        // vehicle_gps_position is what PX4's estimator uses (the sensors module's
        // selection or blend of the receivers, at the receivers' full rate), while
        // sensor_gps is each receiver's raw output, logged at a lower rate by default:
        // the former when the log has it.
        let use_vehicle = self
            .per_topic
            .get(&Topic::VehicleGps)
            .is_some_and(|m| m.values().sum::<u64>() > 0);
        let (gnss_topic, other_gnss) = if use_vehicle {
            (Topic::VehicleGps, Topic::SensorGps)
        } else {
            (Topic::SensorGps, Topic::VehicleGps)
        };
        let gnss = if use_vehicle {
            std::mem::take(&mut self.gnss_vehicle)
        } else {
            std::mem::take(&mut self.gnss_sensor)
        };
        self.fill_counts(gnss_topic, other_gnss);

        let mut backwards = 0u64;
        let mut imu = self.imu;
        backwards += sort_by_time(&mut imu, |r| r.time_us);
        let mut gnss = gnss;
        backwards += sort_by_time(&mut gnss, |r| r.time_us);
        let mut attitude = self.attitude;
        backwards += sort_by_time(&mut attitude, |r| r.time_us);
        let mut baro = self.baro;
        backwards += sort_by_time(&mut baro, |r| r.time_us);
        let mut status = self.status;
        backwards += sort_by_time(&mut status, |s| s.0);
        let mut global = self.global;
        backwards += sort_by_time(&mut global, |g| g.0);
        let mut local = self.local;
        sort_by_time(&mut local, |l| l.0);
        let home_alt_m = self
            .origin_home
            .or(self.origin_local)
            .map_or(0.0, |o| o.alt_msl_m);
        let global = fuse_global(&global, &local, home_alt_m);
        if backwards > 0 {
            self.counts
                .records
                .insert("time_backwards".to_owned(), backwards);
        }
        let (modes, armed) = changes(&status);
        let firmware = firmware(self.sys_name, self.ver_sw, self.ver_sw_release);
        ImportedLog {
            format: LogFormat::ULog,
            autopilot: Autopilot::Px4,
            firmware,
            imu,
            gnss,
            attitude,
            baro,
            global,
            modes,
            armed,
            origin: self.origin_local.or(self.origin_home),
            counts: self.counts,
        }
    }

    fn fill_counts(&mut self, gnss_topic: Topic, other_gnss: Topic) {
        let channels = [
            (Topic::Imu, "imu"),
            (gnss_topic, "gnss"),
            (Topic::Attitude, "attitude"),
            (Topic::Baro, "baro"),
            (Topic::GlobalPosition, "global"),
        ];
        for (topic, key) in channels {
            let per_instance = self.per_topic.remove(&topic).unwrap_or_default();
            self.counts
                .records
                .insert(key.to_owned(), per_instance.values().sum());
            self.counts.instances.insert(key.to_owned(), per_instance);
        }
        for topic in [other_gnss, Topic::Status, Topic::LocalPosition, Topic::Home] {
            if let Some(per_instance) = self.per_topic.get(&topic) {
                self.counts
                    .records
                    .insert(topic.ulog_name().to_owned(), per_instance.values().sum());
            }
        }
        for (key, n) in [
            ("dropout", self.dropouts),
            ("dropout_ms", self.dropout_ms),
            ("logged_string", self.logged_strings),
        ] {
            if n > 0 {
                self.counts.records.insert(key.to_owned(), n);
            }
        }
    }
}

/// The estimator's records with the velocity and heading they lack from the local
/// position nearest in time (module doc), above home by `home_alt_m`.
fn fuse_global(global: &[GlobalRaw], local: &[LocalRaw], home_alt_m: f64) -> Vec<GlobalRecord> {
    let local_vel: Vec<(u64, [f64; 3])> =
        local.iter().filter_map(|l| l.1.map(|v| (l.0, v))).collect();
    let local_heading: Vec<(u64, f64)> =
        local.iter().filter_map(|l| l.2.map(|h| (l.0, h))).collect();
    global
        .iter()
        .map(|&(time_us, [lat_deg, lon_deg, alt_msl_m], vel, yaw)| {
            // No velocity within reach: 0, the position is what the record is for.
            let [vn, ve, vd] = vel
                .or_else(|| nearest(&local_vel, time_us, |v| v.0).map(|v| v.1))
                .unwrap_or([0.0; 3]);
            let heading = yaw.or_else(|| nearest(&local_heading, time_us, |h| h.0).map(|h| h.1));
            GlobalRecord {
                time_us,
                position: GlobalPosition {
                    time_boot_ms: boot_ms(time_us),
                    lat_deg,
                    lon_deg,
                    alt_msl_m,
                    relative_alt_m: alt_msl_m - home_alt_m,
                    vn_m_s: vn,
                    ve_m_s: ve,
                    vd_m_s: vd,
                    heading_deg: heading.map(|h| h.to_degrees().rem_euclid(360.0)),
                },
            }
        })
        .collect()
}

fn in_range(v: f64, (lo, hi): (f64, f64)) -> bool {
    (lo..=hi).contains(&v)
}

/// A valid origin from latitude, longitude (deg) and altitude (m MSL).
fn origin(time_us: u64, lat: Option<f64>, lon: Option<f64>, alt: Option<f64>) -> Option<LogOrigin> {
    let lat_deg = lat.filter(|v| v.is_finite() && v.abs() <= 90.0)?;
    let lon_deg = lon.filter(|v| v.is_finite() && v.abs() <= 180.0)?;
    let alt_msl_m = alt.filter(|v| v.is_finite() && in_range(*v, GNSS_ALT_RANGE_M))?;
    // (0, 0) is an unset reference, not a place anyone flies from.
    if lat_deg == 0.0 && lon_deg == 0.0 {
        return None;
    }
    Some(LogOrigin {
        time_us,
        lat_deg,
        lon_deg,
        alt_msl_m,
    })
}

/// Stable sort by time; returns how many records were earlier than the one before.
fn sort_by_time<T>(records: &mut [T], time: impl Fn(&T) -> u64) -> u64 {
    let backwards = records
        .windows(2)
        .filter(|w| matches!(w, [a, b] if time(b) < time(a)))
        .count();
    records.sort_by_key(&time);
    u64::try_from(backwards).unwrap_or(u64::MAX)
}

/// PX4's `fix_type` (`SensorGps.msg`: 0–1 none, 2 2D, 3 3D, 4 RTCM code differential,
/// 5 RTK float, 6 RTK fixed, 8 extrapolated) as the vocabulary's [`FixType`]. 7 is not
/// a PX4 value and is read as MAVLink's (static); an extrapolated position is not a
/// measurement, so it is no fix. Anything else is `None` (rejected).
fn fix_type(v: i64) -> Option<FixType> {
    Some(match v {
        0 | 1 | 8 => FixType::NoFix,
        2 => FixType::Fix2d,
        3 => FixType::Fix3d,
        4 => FixType::Dgps,
        5 => FixType::RtkFloat,
        6 => FixType::RtkFixed,
        7 => FixType::Static,
        _ => return None,
    })
}

/// Roll, pitch, yaw (rad; Tait-Bryan 3-2-1, yaw clockwise from north) of the rotation
/// body FRD → NED given by the unit Hamilton quaternion (w, x, y, z).
///
/// With the rotation matrix of the quaternion
/// R = [[1−2(y²+z²), 2(xy−wz), 2(xz+wy)], [2(xy+wz), 1−2(x²+z²), 2(yz−wx)],
///      [2(xz−wy), 2(yz+wx), 1−2(x²+y²)]]
/// and R = Rz(ψ)·Ry(θ)·Rx(φ): φ = atan2(R₃₂, R₃₃), θ = asin(−R₃₁), ψ = atan2(R₂₁, R₁₁);
/// at θ = ±90° (within 1e-3 rad) roll is set to 0 and the yaw read from R₁₃, R₂₃. These
/// are the formulas of PX4's own matrix library (`matrix/Dcm.hpp` for R,
/// `matrix/Euler.hpp`, "Euler angle tait-bryan body 3-2-1", for the angles), so the
/// angles are the ones PX4 reports for the same quaternion.
fn euler_321_from_quaternion(w: f64, x: f64, y: f64, z: f64) -> (f64, f64, f64) {
    let r11 = 1.0 - 2.0 * (y * y + z * z);
    let r21 = 2.0 * (x * y + w * z);
    let r31 = 2.0 * (x * z - w * y);
    let r32 = 2.0 * (y * z + w * x);
    let r33 = 1.0 - 2.0 * (x * x + y * y);
    let r13 = 2.0 * (x * z + w * y);
    let r23 = 2.0 * (y * z - w * x);
    let pitch = (-r31).clamp(-1.0, 1.0).asin();
    let half_pi = std::f64::consts::FRAC_PI_2;
    if (pitch - half_pi).abs() < 1e-3 {
        (0.0, pitch, r23.atan2(r13))
    } else if (pitch + half_pi).abs() < 1e-3 {
        (0.0, pitch, (-r23).atan2(-r13))
    } else {
        (r32.atan2(r33), pitch, r21.atan2(r11))
    }
}

/// PX4's `vehicle_status.nav_state` names (`msg/VehicleStatus.msg`). Values whose
/// meaning changed across PX4 versions (6–9, 11, 16) get no name.
fn nav_state_name(n: u8) -> &'static str {
    match n {
        0 => "MANUAL",
        1 => "ALTCTL",
        2 => "POSCTL",
        3 => "AUTO_MISSION",
        4 => "AUTO_LOITER",
        5 => "AUTO_RTL",
        10 => "ACRO",
        12 => "DESCEND",
        13 => "TERMINATION",
        14 => "OFFBOARD",
        15 => "STAB",
        17 => "AUTO_TAKEOFF",
        18 => "AUTO_LAND",
        19 => "AUTO_FOLLOW_TARGET",
        20 => "AUTO_PRECLAND",
        21 => "ORBIT",
        22 => "AUTO_VTOL_TAKEOFF",
        23 => "EXTERNAL1",
        24 => "EXTERNAL2",
        25 => "EXTERNAL3",
        26 => "EXTERNAL4",
        27 => "EXTERNAL5",
        28 => "EXTERNAL6",
        29 => "EXTERNAL7",
        30 => "EXTERNAL8",
        _ => "",
    }
}

/// `arming_state` 2 is ARMED (`VehicleStatus.msg`); older PX4 also has 3,
/// ARMED_ERROR, armed too.
fn is_armed(arming_state: u8) -> bool {
    matches!(arming_state, 2 | 3)
}

/// The first state and every change of mode and of armed, from time-ordered status.
fn changes(status: &[(u64, Option<u8>, Option<u8>)]) -> (Vec<ModeChange>, Vec<ArmedChange>) {
    let mut modes = Vec::new();
    let mut armed = Vec::new();
    let mut last_nav = None;
    let mut last_armed = None;
    for &(time_us, nav, arming) in status {
        if let Some(n) = nav
            && last_nav != Some(n)
        {
            last_nav = Some(n);
            modes.push(ModeChange {
                time_us,
                custom_mode: u32::from(n),
                name: nav_state_name(n).to_owned(),
            });
        }
        if let Some(a) = arming.map(is_armed)
            && last_armed != Some(a)
        {
            last_armed = Some(a);
            armed.push(ArmedChange { time_us, armed: a });
        }
    }
    (modes, armed)
}

/// `sys_name`, the release decoded from `ver_sw_release` (0xAABBCCTT: major, minor,
/// patch, type: ≥ 192 rc, ≥ 128 beta, ≥ 64 alpha, < 64 development, 255 release) and
/// the git hash `ver_sw`, e.g. "PX4 v1.15.0-dev (git cb09dde6…)".
fn firmware(
    sys_name: Option<String>,
    ver_sw: Option<String>,
    release: Option<u32>,
) -> Option<String> {
    let release = release.filter(|r| *r != 0).map(|r| {
        let [major, minor, patch, kind] = r.to_be_bytes();
        let suffix = match kind {
            255 => "",
            192.. => "-rc",
            128.. => "-beta",
            64.. => "-alpha",
            _ => "-dev",
        };
        format!("v{major}.{minor}.{patch}{suffix}")
    });
    let git = ver_sw
        .filter(|s| !s.is_empty())
        .map(|s| format!("(git {s})"));
    let parts: Vec<String> = [sys_name.filter(|s| !s.is_empty()), release, git]
        .into_iter()
        .flatten()
        .collect();
    (!parts.is_empty()).then(|| parts.join(" "))
}

#[cfg(test)]
#[allow(clippy::indexing_slicing)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};
    use std::path::PathBuf;

    // ---------------------------------------------------------------------------
    // A small ULog encoder for synthetic logs.

    /// Bytes of a ULog file under construction, with where each message starts and ends.
    struct Enc {
        buf: Vec<u8>,
        messages: Vec<(usize, usize)>,
    }

    impl Enc {
        fn new() -> Self {
            let mut buf = MAGIC.to_vec();
            buf.push(1);
            buf.extend_from_slice(&1_000u64.to_le_bytes());
            Self {
                buf,
                messages: Vec::new(),
            }
        }

        fn len(&self) -> usize {
            self.buf.len()
        }

        fn message_bytes(typ: u8, payload: &[u8]) -> Vec<u8> {
            let mut m = u16::try_from(payload.len()).unwrap().to_le_bytes().to_vec();
            m.push(typ);
            m.extend_from_slice(payload);
            m
        }

        fn msg(&mut self, typ: u8, payload: &[u8]) -> &mut Self {
            let start = self.buf.len();
            self.buf.extend(Self::message_bytes(typ, payload));
            self.messages.push((start, self.buf.len()));
            self
        }

        fn raw(&mut self, bytes: &[u8]) -> &mut Self {
            self.buf.extend_from_slice(bytes);
            self
        }

        fn flag_bits(&mut self, incompat: [u8; 8]) -> &mut Self {
            let mut p = vec![0u8; 8];
            p.extend_from_slice(&incompat);
            p.extend_from_slice(&[0u8; 24]);
            self.msg(b'B', &p)
        }

        /// Sets `appended_offsets[i]` of the flag bits at offset 16.
        fn set_appended_offset(&mut self, i: usize, offset: usize) {
            let at = FILE_HEADER_LEN + MSG_HEADER_LEN + 16 + 8 * i;
            self.buf[at..at + 8].copy_from_slice(&u64::try_from(offset).unwrap().to_le_bytes());
        }

        fn format(&mut self, text: &str) -> &mut Self {
            self.msg(b'F', text.as_bytes())
        }

        fn key_value(key: &str, value: &[u8]) -> Vec<u8> {
            let mut p = vec![u8::try_from(key.len()).unwrap()];
            p.extend_from_slice(key.as_bytes());
            p.extend_from_slice(value);
            p
        }

        fn info_str(&mut self, name: &str, value: &str) -> &mut Self {
            let key = format!("char[{}] {name}", value.len());
            self.msg(b'I', &Self::key_value(&key, value.as_bytes()))
        }

        fn info_u32(&mut self, name: &str, value: u32) -> &mut Self {
            let key = format!("uint32_t {name}");
            self.msg(b'I', &Self::key_value(&key, &value.to_le_bytes()))
        }

        fn param_i32(&mut self, name: &str, value: i32) -> &mut Self {
            let key = format!("int32_t {name}");
            self.msg(b'P', &Self::key_value(&key, &value.to_le_bytes()))
        }

        fn add(&mut self, multi_id: u8, msg_id: u16, name: &str) -> &mut Self {
            let mut p = vec![multi_id];
            p.extend_from_slice(&msg_id.to_le_bytes());
            p.extend_from_slice(name.as_bytes());
            self.msg(b'A', &p)
        }

        fn data_bytes(msg_id: u16, body: &[u8]) -> Vec<u8> {
            let mut p = msg_id.to_le_bytes().to_vec();
            p.extend_from_slice(body);
            Self::message_bytes(b'D', &p)
        }

        fn data(&mut self, msg_id: u16, body: &[u8]) -> &mut Self {
            let mut p = msg_id.to_le_bytes().to_vec();
            p.extend_from_slice(body);
            self.msg(b'D', &p)
        }

        fn dropout(&mut self, ms: u16) -> &mut Self {
            self.msg(b'O', &ms.to_le_bytes())
        }

        fn sync(&mut self) -> &mut Self {
            self.msg(b'S', &SYNC_MAGIC)
        }

        fn log(&mut self, time_us: u64, text: &str) -> &mut Self {
            let mut p = vec![b'6'];
            p.extend_from_slice(&time_us.to_le_bytes());
            p.extend_from_slice(text.as_bytes());
            self.msg(b'L', &p)
        }
    }

    /// Little-endian topic bytes.
    #[derive(Default)]
    struct Body(Vec<u8>);

    impl Body {
        fn u64(mut self, v: u64) -> Self {
            self.0.extend_from_slice(&v.to_le_bytes());
            self
        }
        fn i32(mut self, v: i32) -> Self {
            self.0.extend_from_slice(&v.to_le_bytes());
            self
        }
        fn f32(mut self, v: f32) -> Self {
            self.0.extend_from_slice(&v.to_le_bytes());
            self
        }
        fn f64(mut self, v: f64) -> Self {
            self.0.extend_from_slice(&v.to_le_bytes());
            self
        }
        fn u8(mut self, v: u8) -> Self {
            self.0.push(v);
            self
        }
    }

    const IMU0: u16 = 0;
    const IMU1: u16 = 1;
    const GPS: u16 = 2;
    const ATT: u16 = 3;
    const AIR: u16 = 4;
    const STATUS: u16 = 5;
    const LPOS: u16 = 6;
    const SENSOR_GPS: u16 = 7;

    /// Formats in the shape of PX4's: a nested type ahead of the accelerometer (its size
    /// places the fields after it), trailing padding that the data omits.
    const FORMATS: &[&str] = &[
        "vec3:float x;float y;float z;",
        "sensor_combined:uint64_t timestamp;vec3 gyro_rad;int32_t accelerometer_timestamp_relative;\
         float[3] accelerometer_m_s2;uint8_t[4] _padding0;",
        "vehicle_gps_position:uint64_t timestamp;int32_t lat;int32_t lon;int32_t alt;float eph;\
         float epv;float hdop;float vel_m_s;float cog_rad;uint8_t fix_type;uint8_t satellites_used;\
         uint8_t[2] _padding0;",
        "sensor_gps:uint64_t timestamp;double latitude_deg;double longitude_deg;double altitude_msl_m;\
         double altitude_ellipsoid_m;float eph;float epv;float s_variance_m_s;uint8_t fix_type;\
         uint8_t satellites_used;uint8_t[2] _padding0;",
        "vehicle_attitude:uint64_t timestamp;float[4] q;",
        "vehicle_air_data:uint64_t timestamp;float baro_pressure_pa;uint8_t[4] _padding0;",
        "vehicle_status:uint64_t timestamp;uint8_t nav_state;uint8_t arming_state;uint8_t[6] _padding0;",
        "vehicle_local_position:uint64_t timestamp;double ref_lat;double ref_lon;float ref_alt;\
         bool xy_global;uint8_t[3] _padding0;",
    ];

    /// Definitions and subscriptions; `incompat` for the flag bits.
    fn base(incompat: [u8; 8]) -> Enc {
        let mut e = Enc::new();
        e.flag_bits(incompat);
        for f in FORMATS {
            e.format(&f.split_whitespace().collect::<Vec<_>>().join(" "));
        }
        e.info_str("sys_name", "PX4")
            .info_str("ver_sw", "0123abcd")
            .info_u32("ver_sw_release", 0x010e_03ff)
            .param_i32("SYS_AUTOSTART", 4001)
            .add(0, IMU0, "sensor_combined")
            .add(1, IMU1, "sensor_combined")
            .add(0, GPS, "vehicle_gps_position")
            .add(0, ATT, "vehicle_attitude")
            .add(0, AIR, "vehicle_air_data")
            .add(0, STATUS, "vehicle_status")
            .add(0, LPOS, "vehicle_local_position");
        e
    }

    fn imu(t: u64, accel: [f32; 3]) -> Vec<u8> {
        let b = Body::default().u64(t).f32(0.01).f32(0.02).f32(0.03).i32(0);
        b.f32(accel[0]).f32(accel[1]).f32(accel[2]).0
    }

    fn gps_old(t: u64, lat_e7: i32, lon_e7: i32, alt_mm: i32, fix: u8) -> Vec<u8> {
        let b = Body::default().u64(t).i32(lat_e7).i32(lon_e7).i32(alt_mm);
        let b = b.f32(0.8).f32(1.2).f32(0.0).f32(3.0).f32(-FRAC_PI_2 as f32);
        b.u8(fix).u8(12).0
    }

    fn gps_new(t: u64, lat: f64, lon: f64, alt: f64, fix: u8) -> Vec<u8> {
        let b = Body::default()
            .u64(t)
            .f64(lat)
            .f64(lon)
            .f64(alt)
            .f64(alt + 48.0);
        b.f32(0.5).f32(0.9).f32(0.2).u8(fix).u8(9).0
    }

    fn att(t: u64, q: [f32; 4]) -> Vec<u8> {
        Body::default()
            .u64(t)
            .f32(q[0])
            .f32(q[1])
            .f32(q[2])
            .f32(q[3])
            .0
    }

    fn air(t: u64, pa: f32) -> Vec<u8> {
        Body::default().u64(t).f32(pa).0
    }

    fn status(t: u64, nav: u8, arming: u8) -> Vec<u8> {
        Body::default().u64(t).u8(nav).u8(arming).0
    }

    fn lpos(t: u64, lat: f64, lon: f64, alt: f32, xy_global: bool) -> Vec<u8> {
        let b = Body::default().u64(t).f64(lat).f64(lon).f32(alt);
        b.u8(u8::from(xy_global)).0
    }

    const REST: [f32; 3] = [0.1, -0.2, -9.81];
    const OTHER_IMU: [f32; 3] = [0.0, 0.0, -1.0];

    /// A log with two sensor_combined instances, every channel, a dropout, a logged
    /// string and a sync; then a message cut in half and appended data after it.
    /// Returns the log, where the cut message starts and where the appended data starts.
    fn synthetic() -> (Enc, usize, usize) {
        let mut e = base([INCOMPAT0_DATA_APPENDED, 0, 0, 0, 0, 0, 0, 0]);
        for i in 0..10 {
            e.data(IMU0, &imu(1_000 + 4_000 * i, REST));
        }
        for i in 0..7 {
            e.data(IMU1, &imu(1_500 + 4_000 * i, OTHER_IMU));
        }
        for i in 0..3 {
            e.data(
                GPS,
                &gps_old(2_000 + 100_000 * i, 473_977_418, 85_455_939, 488_000, 3),
            );
        }
        e.dropout(50).log(1_234, "hello");
        e.sync();
        for i in 0..3 {
            e.data(ATT, &att(3_000 + 10_000 * i, [1.0, 0.0, 0.0, 0.0]));
            e.data(AIR, &air(3_500 + 10_000 * i, 95_600.0));
        }
        e.data(STATUS, &status(4_000, 4, 1))
            .data(STATUS, &status(5_000, 4, 2))
            .data(STATUS, &status(6_000, 17, 2));
        e.data(LPOS, &lpos(7_000, 0.0, 0.0, 0.0, false))
            .data(LPOS, &lpos(8_000, 47.0, 8.0, 400.0, true));
        let cut_start = e.len();
        let whole = Enc::data_bytes(IMU0, &imu(45_000, REST));
        e.raw(&whole[..whole.len() / 2]);
        let appended = e.len();
        e.set_appended_offset(0, appended);
        e.data(IMU0, &imu(50_000, REST))
            .data(IMU0, &imu(54_000, REST))
            .data(IMU1, &imu(50_500, OTHER_IMU));
        (e, cut_start, appended)
    }

    fn record(log: &ImportedLog, key: &str) -> u64 {
        log.counts.records.get(key).copied().unwrap_or(0)
    }

    fn damage(c: &ImportCounts) -> u64 {
        c.skipped_bytes + c.unknown_type + c.bad_records + c.rejected_values
    }

    #[test]
    fn synthetic_log_two_instances_appended_data_and_dropout() {
        let (e, cut_start, appended) = synthetic();
        let log = read(&e.buf).unwrap();
        let c = &log.counts;
        assert_eq!(record(&log, "imu"), 20);
        assert_eq!(c.instances["imu"], BTreeMap::from([(0, 12), (1, 8)]));
        // Only the primary instance reaches the vocabulary, appended samples included.
        assert_eq!(log.imu.len(), 12);
        assert!(
            log.imu
                .iter()
                .all(|r| r.specific_force_frd_m_s2[2] == f64::from(REST[2]))
        );
        assert!(log.imu.iter().all(|r| r.source == ImuSource::FlightLog));
        assert_eq!(log.imu.last().unwrap().time_us, 54_000);
        assert!(log.imu.windows(2).all(|w| w[0].time_us <= w[1].time_us));
        // The message cut by the appended data is dropped, its bytes counted.
        assert_eq!(
            c.skipped_bytes,
            u64::try_from(appended - cut_start).unwrap()
        );
        assert!(!c.truncated);
        assert_eq!(
            (c.bad_records, c.unknown_type, c.rejected_values),
            (0, 0, 0)
        );
        assert_eq!(
            (record(&log, "dropout"), record(&log, "dropout_ms")),
            (1, 50)
        );
        assert_eq!(record(&log, "logged_string"), 1);

        assert_eq!(record(&log, "gnss"), 3);
        let fix = log.gnss[0];
        assert_eq!(fix.fix_type, FixType::Fix3d);
        assert!((fix.lat_deg - 47.397_741_8).abs() < 1e-9);
        assert!((fix.lon_deg - 8.545_593_9).abs() < 1e-9);
        assert!((fix.alt_msl_m - 488.0).abs() < 1e-9);
        assert_eq!(fix.hdop, None, "PX4's unset DOP (0) is None, not a zero");
        assert!((fix.h_acc_m.unwrap() - 0.8).abs() < 1e-6);
        assert!((fix.v_acc_m.unwrap() - 1.2).abs() < 1e-6);
        assert!((fix.ground_speed_m_s.unwrap() - 3.0).abs() < 1e-6);
        assert!(
            (fix.course_deg.unwrap() - 270.0).abs() < 1e-4,
            "−π/2 is west"
        );
        assert_eq!(fix.satellites_visible, Some(12));

        assert_eq!((log.attitude.len(), log.baro.len()), (3, 3));
        assert!((log.baro[0].pressure_hpa - 956.0).abs() < 1e-9);
        let names: Vec<&str> = log.modes.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(names, ["AUTO_LOITER", "AUTO_TAKEOFF"]);
        assert_eq!(
            (log.modes[1].time_us, log.modes[1].custom_mode),
            (6_000, 17)
        );
        let armed: Vec<(u64, bool)> = log.armed.iter().map(|a| (a.time_us, a.armed)).collect();
        assert_eq!(armed, [(4_000, false), (5_000, true)]);
        let origin = log.origin.unwrap();
        assert_eq!(
            (origin.time_us, origin.lat_deg, origin.lon_deg),
            (8_000, 47.0, 8.0)
        );
        assert_eq!(log.firmware.as_deref(), Some("PX4 v1.14.3 (git 0123abcd)"));
        assert_eq!(
            (log.format, log.autopilot),
            (LogFormat::ULog, Autopilot::Px4)
        );
    }

    #[test]
    fn synthetic_log_cut_at_every_offset() {
        let (e, cut_start, _) = synthetic();
        for cut in FILE_HEADER_LEN..=e.len() {
            let log = read(&e.buf[..cut]).unwrap();
            if cut < cut_start {
                let inside = e.messages.iter().any(|&(s, end)| s < cut && cut < end);
                assert_eq!(log.counts.truncated, inside, "cut at {cut}");
                assert_eq!(
                    log.counts.bad_records + log.counts.unknown_type,
                    0,
                    "cut at {cut}"
                );
            }
        }
    }

    #[test]
    fn unknown_incompatible_bits_are_refused_by_name() {
        let e = base([0b11, 0, 0, 0x80, 0, 0, 0, 0]);
        let err = read(&e.buf).unwrap_err();
        let expected = vec![FlagBit { byte: 0, bit: 1 }, FlagBit { byte: 3, bit: 7 }];
        assert_eq!(err, ULogError::IncompatibleFlags { unknown: expected });
        // The known bit alone (appended data) is fine, with no offset set.
        assert!(read(&base([1, 0, 0, 0, 0, 0, 0, 0]).buf).is_ok());
    }

    #[test]
    fn inputs_that_are_not_ulog_are_named() {
        assert_eq!(read(&[]).unwrap_err(), ULogError::Empty);
        let dataflash = [0xA3, 0x95, 0x80, 0x80, 0x59, 0x46, 0x4d, 0x54, 0x00];
        assert_eq!(read(&dataflash).unwrap_err(), ULogError::DataFlash);
        let garbage: Vec<u8> = (0u8..64).collect();
        assert_eq!(
            read(&garbage).unwrap_err(),
            ULogError::NotULog {
                first_bytes: "00 01 02 03 04 05 06 07".to_owned()
            }
        );
        assert_eq!(
            read(&MAGIC[..5]).unwrap_err(),
            ULogError::TooShort { len: 5 }
        );
        let e = base([0; 8]);
        assert_eq!(
            read(&e.buf[..12]).unwrap_err(),
            ULogError::TooShort { len: 12 }
        );
        assert!(looks_like(&e.buf));
        assert!(!looks_like(&e.buf[..12]) && !looks_like(&dataflash) && !looks_like(&garbage));
        // A bare header is a readable, empty log.
        let log = read(&e.buf[..FILE_HEADER_LEN]).unwrap();
        assert!(log.imu.is_empty() && !log.counts.truncated);
    }

    #[test]
    fn unknown_message_type_and_msg_id_are_skipped_and_counted() {
        let mut e = base([0; 8]);
        e.data(IMU0, &imu(1_000, REST));
        e.msg(b'X', b"a message type from a future ULog");
        e.data(IMU0, &imu(2_000, REST));
        e.data(42, &imu(2_500, REST));
        e.data(IMU0, &imu(3_000, REST));
        let log = read(&e.buf).unwrap();
        assert_eq!(log.imu.len(), 3);
        assert_eq!(log.counts.unknown_type, 2);
        assert_eq!((log.counts.skipped_bytes, log.counts.bad_records), (0, 0));
    }

    #[test]
    fn garbage_is_skipped_by_resyncing_on_the_sync_magic() {
        let mut e = base([0; 8]);
        e.data(IMU0, &imu(1_000, REST));
        e.raw(&[0xEE; 57]);
        e.sync();
        e.data(IMU0, &imu(2_000, REST));
        let log = read(&e.buf).unwrap();
        assert_eq!(log.imu.len(), 2);
        assert!(log.counts.bad_records + log.counts.unknown_type >= 1);
        // The garbage; the sync message is read as a message.
        assert_eq!(log.counts.skipped_bytes, 57);
    }

    #[test]
    fn garbage_is_skipped_by_resyncing_on_chained_headers_without_sync() {
        let mut e = base([0; 8]);
        e.data(IMU0, &imu(1_000, REST));
        let mut rng = XorShift(7);
        let garbage: Vec<u8> = (0..300).map(|_| rng.next().to_le_bytes()[0]).collect();
        e.raw(&garbage);
        for i in 0..5 {
            e.data(IMU0, &imu(2_000 + 1_000 * i, REST));
        }
        let log = read(&e.buf).unwrap();
        assert!(log.imu.len() >= 5, "{} samples", log.imu.len());
        assert!(log.counts.skipped_bytes >= 250, "{:?}", log.counts);
        // A data message whose size does not match its format is bad, not believed.
        let mut e = base([0; 8]);
        let mut short = imu(1_000, REST);
        short.truncate(20);
        e.data(IMU0, &short).data(IMU0, &imu(2_000, REST));
        let log = read(&e.buf).unwrap();
        assert_eq!((log.imu.len(), log.counts.bad_records), (1, 1));
        assert_eq!(record(&log, "imu"), 1);
    }

    #[test]
    fn bad_values_are_counted_and_their_samples_skipped() {
        let mut e = base([0; 8]);
        e.data(IMU0, &imu(1_000, REST))
            .data(IMU0, &imu(2_000, [f32::NAN, 0.0, -9.8]))
            .data(IMU0, &imu(3_000, [0.0, f32::INFINITY, -9.8]))
            .data(IMU0, &imu(4_000, [0.0, 0.0, -5_000.0]))
            .data(IMU0, &imu(0, REST))
            .data(IMU1, &imu(5_000, [f32::NAN; 3]));
        e.data(GPS, &gps_old(1_000, 950_000_000, 0, 0, 3))
            .data(GPS, &gps_old(2_000, 10, 10, 10, 99));
        e.data(ATT, &att(1_000, [2.0, 0.0, 0.0, 0.0]))
            .data(ATT, &att(2_000, [f32::NAN, 0.0, 0.0, 0.0]));
        e.data(AIR, &air(1_000, f32::NAN))
            .data(AIR, &air(2_000, 0.0));
        let log = read(&e.buf).unwrap();
        // Counted as records (as pyulog counts them), rejected before the vocabulary.
        assert_eq!(record(&log, "imu"), 6);
        assert_eq!(log.imu.len(), 1);
        assert_eq!(record(&log, "gnss"), 2);
        assert!(log.gnss.is_empty() && log.attitude.is_empty() && log.baro.is_empty());
        // The non-primary instance is counted, never decoded.
        assert_eq!(log.counts.rejected_values, 4 + 2 + 2 + 2);
    }

    #[test]
    fn sensor_gps_is_read_alone_and_vehicle_gps_position_preferred() {
        let mut e = base([0; 8]);
        e.add(0, SENSOR_GPS, "sensor_gps");
        e.data(SENSOR_GPS, &gps_new(1_000, 47.5, 8.5, 500.0, 6));
        let log = read(&e.buf).unwrap();
        assert_eq!(record(&log, "gnss"), 1);
        let fix = log.gnss[0];
        assert_eq!(
            (fix.lat_deg, fix.lon_deg, fix.alt_msl_m),
            (47.5, 8.5, 500.0)
        );
        assert_eq!(fix.alt_ellipsoid_m, Some(548.0));
        assert_eq!(fix.fix_type, FixType::RtkFixed);
        assert!((fix.vel_acc_m_s.unwrap() - 0.2).abs() < 1e-6);
        assert_eq!(fix.ground_speed_m_s, None);

        e.data(GPS, &gps_old(2_000, 100_000_000, 200_000_000, 0, 2));
        let log = read(&e.buf).unwrap();
        assert_eq!((record(&log, "gnss"), record(&log, "sensor_gps")), (1, 1));
        assert_eq!(log.gnss[0].fix_type, FixType::Fix2d);
        assert!((log.gnss[0].lat_deg - 10.0).abs() < 1e-12);
    }

    #[test]
    fn multi_info_defaults_tagged_strings_and_remove_are_read() {
        let mut e = base([0; 8]);
        let multi = Enc::key_value("char[5] perf_top", b"cpu 1");
        let mut m = vec![0u8];
        m.extend_from_slice(&multi);
        e.msg(b'M', &m);
        m[0] = 1;
        e.msg(b'M', &m);
        let mut q = vec![0b11u8];
        q.extend_from_slice(&Enc::key_value(
            "float MPC_XY_VEL_MAX",
            &12f32.to_le_bytes(),
        ));
        e.msg(b'Q', &q);
        let mut c = vec![b'4'];
        c.extend_from_slice(&7u16.to_le_bytes());
        c.extend_from_slice(&9_000u64.to_le_bytes());
        c.extend_from_slice(b"tagged");
        e.msg(b'C', &c);
        e.data(IMU0, &imu(1_000, REST));
        e.msg(b'R', &IMU0.to_le_bytes());
        e.data(IMU0, &imu(2_000, REST));
        e.param_i32("SYS_AUTOSTART", 4002);
        e.data(GPS, &gps_old(3_000, 1, 1, 1, 3));
        let log = read(&e.buf).unwrap();
        // After the remove, the topic's data is bad (its subscription is gone).
        assert_eq!(log.imu.len(), 1);
        assert_eq!(log.counts.bad_records, 1);
        assert_eq!((log.counts.unknown_type, log.counts.skipped_bytes), (0, 0));
        assert_eq!((record(&log, "logged_string"), log.gnss.len()), (1, 1));
    }

    #[test]
    fn appended_offsets_that_make_no_sense_are_counted_and_ignored() {
        let mut e = base([INCOMPAT0_DATA_APPENDED, 0, 0, 0, 0, 0, 0, 0]);
        e.data(IMU0, &imu(1_000, REST));
        // Inside the flag bits themselves.
        e.set_appended_offset(0, 20);
        let log = read(&e.buf).unwrap();
        assert_eq!((log.imu.len(), log.counts.bad_records), (1, 1));
        // Past the end of a cut copy: nothing appended to read.
        e.set_appended_offset(0, e.len() + 100);
        let log = read(&e.buf).unwrap();
        assert_eq!((log.imu.len(), damage(&log.counts)), (1, 0));
    }

    #[test]
    fn records_out_of_time_order_are_sorted_and_counted() {
        let mut e = base([0; 8]);
        for t in [1_000, 3_000, 2_000, 4_000] {
            e.data(IMU0, &imu(t, REST));
        }
        let log = read(&e.buf).unwrap();
        let times: Vec<u64> = log.imu.iter().map(|r| r.time_us).collect();
        assert_eq!(times, [1_000, 2_000, 3_000, 4_000]);
        assert_eq!(record(&log, "time_backwards"), 1);
    }

    #[test]
    fn relative_accelerometer_time_and_narrow_timestamps() {
        let mut e = Enc::new();
        e.format("sensor_combined:uint32_t timestamp;int32_t accelerometer_timestamp_relative;float[3] accelerometer_m_s2;");
        e.add(0, 0, "sensor_combined");
        let sample = |t: u32, rel: i32| {
            let b = Body::default()
                .i32(i32::from_le_bytes(t.to_le_bytes()))
                .i32(rel);
            b.f32(0.0).f32(0.0).f32(-9.8).0
        };
        e.data(0, &sample(u32::MAX - 999, -500))
            .data(0, &sample(1_000, 0))
            .data(0, &sample(2_000, i32::MAX));
        let log = read(&e.buf).unwrap();
        let times: Vec<u64> = log.imu.iter().map(|r| r.time_us).collect();
        // The u32 stamp wraps; the first sample is 500 µs before its stamp; the third's
        // relative time is PX4's RELATIVE_TIMESTAMP_INVALID: its values are invalid.
        assert_eq!(times, [u64::from(u32::MAX) - 1_499, (1u64 << 32) + 1_000]);
        assert_eq!(log.counts.rejected_values, 1);
    }

    #[test]
    fn formats_with_nesting_padding_and_cycles() {
        let mut r = Reader::new(&[]);
        for f in [
            "inner:uint16_t a;uint8_t[3] _padding0;",
            "outer:uint64_t timestamp;inner[2] pair;float x;uint8_t[4] _padding0;",
            "loop_a:loop_b b;",
            "loop_b:loop_a a;",
            "uses_loop:uint64_t timestamp;loop_a l;",
        ] {
            r.on_format(f.as_bytes()).unwrap();
        }
        let l = r.layout("outer").unwrap();
        assert_eq!(
            (l.size_min, l.size_full),
            (8 + 2 * 5 + 4, 8 + 2 * 5 + 4 + 4)
        );
        assert_eq!(l.get("x").map(|f| f.offset), Some(18));
        assert_eq!(
            l.get("pair"),
            None,
            "a nested field is not read as a number"
        );
        assert!(r.layout("uses_loop").is_none());
        assert!(r.layout("undefined").is_none());
        assert!(parse_format("no_colon").is_none());
        assert!(parse_format("x:float[0] a;").is_none());
        assert!(parse_format("x:float[99999999] a;").is_none());
    }

    // ---------------------------------------------------------------------------
    // Attitude

    /// The Hamilton quaternion of roll, pitch, yaw (Tait-Bryan 3-2-1).
    fn quaternion_from_euler(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
        let (sr, cr) = (roll / 2.0).sin_cos();
        let (sp, cp) = (pitch / 2.0).sin_cos();
        let (sy, cy) = (yaw / 2.0).sin_cos();
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    }

    /// v rotated by the unit quaternion q (v' = q v q*).
    fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
        let [w, x, y, z] = q;
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let u = [x, y, z];
        let t = cross(u, v).map(|c| 2.0 * c);
        let ut = cross(u, t);
        [0, 1, 2].map(|i| v[i] + w * t[i] + ut[i])
    }

    fn angle_diff(a: f64, b: f64) -> f64 {
        (a - b + PI).rem_euclid(2.0 * PI) - PI
    }

    #[test]
    fn euler_angles_of_known_rotations() {
        let (r, p, y) = euler_321_from_quaternion(1.0, 0.0, 0.0, 0.0);
        assert!(r.abs() < 1e-12 && p.abs() < 1e-12 && y.abs() < 1e-12);
        // Yaw +90°: the nose (body x, forward) points east (NED y): clockwise from north.
        let q = quaternion_from_euler(0.0, 0.0, FRAC_PI_2);
        let nose = rotate(q, [1.0, 0.0, 0.0]);
        assert!((nose[1] - 1.0).abs() < 1e-12);
        let (_, _, yaw) = euler_321_from_quaternion(q[0], q[1], q[2], q[3]);
        assert!((yaw - FRAC_PI_2).abs() < 1e-12);
        // Pitch +30°: the nose goes up (NED z negative).
        let q = quaternion_from_euler(0.0, 30f64.to_radians(), 0.0);
        assert!(rotate(q, [1.0, 0.0, 0.0])[2] < -0.49);
        // Roll +20°: the right wing (body y) goes down (NED z positive).
        let q = quaternion_from_euler(20f64.to_radians(), 0.0, 0.0);
        assert!(rotate(q, [0.0, 1.0, 0.0])[2] > 0.34);
        let (roll, _, _) = euler_321_from_quaternion(q[0], q[1], q[2], q[3]);
        assert!((roll - 20f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn euler_angles_round_trip_and_gimbal_lock() {
        for roll_deg in (-175..=175).step_by(35) {
            for pitch_deg in (-85..=85).step_by(17) {
                for yaw_deg in (-180..=180).step_by(30) {
                    let want = [roll_deg, pitch_deg, yaw_deg].map(|d| f64::from(d).to_radians());
                    let q = quaternion_from_euler(want[0], want[1], want[2]);
                    let (r, p, y) = euler_321_from_quaternion(q[0], q[1], q[2], q[3]);
                    for (got, want) in [r, p, y].into_iter().zip(want) {
                        assert!(angle_diff(got, want).abs() < 1e-9, "{want} vs {got}");
                    }
                    // −q is the same rotation.
                    let (r2, p2, y2) = euler_321_from_quaternion(-q[0], -q[1], -q[2], -q[3]);
                    assert!(
                        angle_diff(r, r2).abs() + (p - p2).abs() + angle_diff(y, y2).abs() < 1e-9
                    );
                }
            }
        }
        // Pitch ±90°: roll and yaw are one degree of freedom; the angles returned
        // must still give the same rotation.
        for pitch in [FRAC_PI_2, -FRAC_PI_2] {
            let q = quaternion_from_euler(0.4, pitch, 1.1);
            let (r, p, y) = euler_321_from_quaternion(q[0], q[1], q[2], q[3]);
            assert_eq!(r, 0.0);
            let back = quaternion_from_euler(r, p, y);
            for v in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] {
                let (a, b) = (rotate(q, v), rotate(back, v));
                assert!((0..3).all(|i| (a[i] - b[i]).abs() < 1e-6), "{a:?} vs {b:?}");
            }
        }
    }

    // ---------------------------------------------------------------------------
    // Real logs (../shared/data/reallogs, or $DRIFTGUARD_DATA/reallogs)

    const SITL_LOG: &str = "6ba1abc7-b433-4029-b8f5-3b2bb12d3b6c.ulg";
    const EVENTS_LOG: &str = "sample_px4_events.ulg";

    fn real_log(name: &str) -> Option<Vec<u8>> {
        let dir = std::env::var("DRIFTGUARD_DATA")
            .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data").to_owned());
        let path = PathBuf::from(dir).join("reallogs").join(name);
        match std::fs::read(&path) {
            Ok(bytes) => Some(bytes),
            Err(_) => {
                println!("skipping: {} is absent", path.display());
                None
            }
        }
    }

    fn median_rate_hz(times: impl Iterator<Item = u64>) -> f64 {
        let times: Vec<u64> = times.collect();
        let mut dt: Vec<u64> = times.windows(2).map(|w| w[1] - w[0]).collect();
        dt.sort_unstable();
        1e6 / dt[dt.len() / 2] as f64
    }

    /// Mean specific force of the IMU samples in the first `span_us` of the log.
    fn mean_force_at_start(log: &ImportedLog, span_us: u64) -> [f64; 3] {
        let t0 = log.imu[0].time_us;
        let early: Vec<&ImuRecord> = log
            .imu
            .iter()
            .filter(|r| r.time_us < t0 + span_us)
            .collect();
        let n = early.len() as f64;
        [0, 1, 2].map(|i| {
            early
                .iter()
                .map(|r| r.specific_force_frd_m_s2[i])
                .sum::<f64>()
                / n
        })
    }

    fn assert_clean_and_ordered(log: &ImportedLog) {
        let c = &log.counts;
        assert_eq!(damage(c), 0, "{c:?}");
        assert!(!c.truncated);
        assert!(log.imu.windows(2).all(|w| w[0].time_us <= w[1].time_us));
        assert!(log.gnss.windows(2).all(|w| w[0].time_us <= w[1].time_us));
    }

    #[test]
    fn real_sitl_log_reads_like_pyulog() {
        let Some(bytes) = real_log(SITL_LOG) else {
            return;
        };
        let log = read(&bytes).unwrap();
        assert_clean_and_ordered(&log);
        // pyulog 1.3: len(data['timestamp']) summed over multi_ids.
        for (key, n) in [
            ("imu", 4445),
            ("gnss", 260),
            ("attitude", 779),
            ("baro", 2295),
        ] {
            assert_eq!(record(&log, key), n, "{key}");
        }
        assert_eq!(
            (
                log.imu.len(),
                log.gnss.len(),
                log.attitude.len(),
                log.baro.len()
            ),
            (4445, 260, 779, 2295)
        );
        let imu_hz = median_rate_hz(log.imu.iter().map(|r| r.time_us));
        assert!((200.0..230.0).contains(&imu_hz), "IMU {imu_hz} Hz");
        let gps_hz = median_rate_hz(log.gnss.iter().map(|r| r.time_us));
        assert!((9.5..10.5).contains(&gps_hz), "GPS {gps_hz} Hz");
        assert!(log.gnss.iter().all(|g| g.fix_type == FixType::Fix3d));
        // On the ground throughout: |f| ≈ g, pointing up (z negative in FRD).
        let f = mean_force_at_start(&log, u64::MAX / 2);
        let norm = f.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!((norm - 9.8).abs() < 0.15 && f[2] < -9.6, "{f:?}");
        let o = log.origin.unwrap();
        assert!((o.lat_deg - 40.7423).abs() < 1e-3 && (o.lon_deg + 74.1793).abs() < 1e-3);
        assert!(
            log.firmware
                .as_deref()
                .is_some_and(|s| s.starts_with("PX4 v1.8.0"))
        );
        assert_eq!(log.modes.len(), 1);
        assert_eq!(log.modes[0].name, "AUTO_RTL");
        assert_eq!(
            log.armed.iter().map(|a| a.armed).collect::<Vec<_>>(),
            [false]
        );
        assert!(
            log.baro
                .iter()
                .all(|b| (900.0..1100.0).contains(&b.pressure_hpa))
        );
    }

    #[test]
    fn real_events_log_reads_like_pyulog() {
        let Some(bytes) = real_log(EVENTS_LOG) else {
            return;
        };
        let log = read(&bytes).unwrap();
        assert_clean_and_ordered(&log);
        for (key, n) in [
            ("imu", 7783),
            ("gnss", 583),
            ("attitude", 622),
            ("baro", 623),
        ] {
            assert_eq!(record(&log, key), n, "{key}");
        }
        // Both GNSS topics are logged; vehicle_gps_position is the one read.
        assert_eq!(record(&log, "sensor_gps"), 31);
        let imu_hz = median_rate_hz(log.imu.iter().map(|r| r.time_us));
        assert!((245.0..255.0).contains(&imu_hz), "IMU {imu_hz} Hz");
        let gps_hz = median_rate_hz(log.gnss.iter().map(|r| r.time_us));
        assert!((18.0..20.5).contains(&gps_hz), "GPS {gps_hz} Hz");
        let fixes = log.gnss.iter().filter(|g| g.fix_type.is_3d()).count();
        let share = fixes as f64 / log.gnss.len() as f64;
        assert!(
            (0.70..0.76).contains(&share),
            "3-D fix in {share} of samples"
        );
        let f = mean_force_at_start(&log, 1_000_000);
        let norm = f.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!((norm - 9.8).abs() < 0.15 && f[2] < -9.6, "{f:?}");
        let a = log.attitude[0];
        assert!(a.roll_rad.abs() < 0.05 && a.pitch_rad.abs() < 0.05);
        let names: Vec<&str> = log.modes.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "AUTO_LOITER",
                "AUTO_TAKEOFF",
                "AUTO_LOITER",
                "AUTO_RTL",
                "AUTO_LOITER"
            ]
        );
        let armed: Vec<bool> = log.armed.iter().map(|a| a.armed).collect();
        assert_eq!(armed, [false, true, false]);
        let o = log.origin.unwrap();
        assert!((o.lat_deg - 47.397_741_8).abs() < 1e-6 && (o.alt_msl_m - 487.96).abs() < 0.01);
    }

    #[test]
    fn real_logs_global_position() {
        for name in [SITL_LOG, EVENTS_LOG] {
            let Some(bytes) = real_log(name) else {
                return;
            };
            let log = read(&bytes).unwrap();
            let (moving, headed) = crate::logs::assert_global_near_first_fix(&log, 1_000.0, name);
            assert_eq!(record(&log, "global"), log.global.len() as u64, "{name}");
            assert!(moving > 0 && headed == log.global.len(), "{name}");
        }
    }

    /// (start, end) of each message of a clean file.
    fn message_spans(bytes: &[u8]) -> Vec<(usize, usize)> {
        let mut spans = Vec::new();
        let mut pos = FILE_HEADER_LEN;
        while pos + MSG_HEADER_LEN <= bytes.len() {
            let size = usize::from(u16::from_le_bytes([bytes[pos], bytes[pos + 1]]));
            let end = pos + MSG_HEADER_LEN + size;
            spans.push((pos, end));
            pos = end;
        }
        spans
    }

    #[test]
    fn real_logs_cut_mid_message_are_truncated() {
        for name in [SITL_LOG, EVENTS_LOG] {
            let Some(bytes) = real_log(name) else {
                return;
            };
            let full = read(&bytes).unwrap();
            let spans = message_spans(&bytes);
            let n = spans.len();
            for k in [
                0,
                1,
                2,
                5,
                n / 7,
                2 * n / 7,
                3 * n / 7,
                4 * n / 7,
                5 * n / 7,
                6 * n / 7,
                n - 1,
            ] {
                let (start, end) = spans[k];
                for cut in [start + 1, start + 3, (start + end) / 2, end - 1] {
                    if cut <= start || cut >= end {
                        continue;
                    }
                    let log = read(&bytes[..cut]).unwrap();
                    assert!(log.counts.truncated, "{name} cut at {cut}");
                    assert_eq!(
                        log.counts.bad_records + log.counts.unknown_type,
                        0,
                        "{name} cut at {cut}"
                    );
                    assert!(log.imu.len() <= full.imu.len());
                }
                let log = read(&bytes[..start]).unwrap();
                assert!(!log.counts.truncated, "{name} cut at the boundary {start}");
            }
        }
    }

    /// Marsaglia's xorshift64: the tests' seeded positions and bytes.
    struct XorShift(u64);

    impl XorShift {
        fn next(&mut self) -> u64 {
            let mut x = self.0;
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            self.0 = x;
            x
        }

        fn below(&mut self, n: usize) -> usize {
            usize::try_from(self.next() % u64::try_from(n).unwrap()).unwrap()
        }
    }

    fn assert_sane(log: &ImportedLog) {
        for r in &log.imu {
            assert!(r.specific_force_frd_m_s2.iter().all(|v| v.is_finite()));
        }
        for g in &log.gnss {
            assert!(g.lat_deg.abs() <= 90.0 && g.lon_deg.abs() <= 180.0 && g.alt_msl_m.is_finite());
        }
        for a in &log.attitude {
            assert!(a.roll_rad.is_finite() && a.pitch_rad.is_finite() && a.yaw_rad.is_finite());
        }
        assert!(
            log.baro
                .iter()
                .all(|b| b.pressure_hpa > 0.0 && b.pressure_hpa.is_finite())
        );
        assert!(log.imu.windows(2).all(|w| w[0].time_us <= w[1].time_us));
    }

    #[test]
    fn real_logs_with_flipped_bytes_never_panic() {
        let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
        let mut total_damage = 0;
        for name in [SITL_LOG, EVENTS_LOG] {
            let Some(clean) = real_log(name) else {
                return;
            };
            for trial in 0..12 {
                let mut bytes = clean.clone();
                // A third of the trials hit the definitions (formats, subscriptions).
                let span = if trial % 3 == 0 {
                    100_000.min(bytes.len())
                } else {
                    bytes.len()
                };
                let flips = [1, 4, 16, 64][trial % 4];
                for _ in 0..flips {
                    let at = FILE_HEADER_LEN + rng.below(span - FILE_HEADER_LEN);
                    bytes[at] ^= 1 << rng.below(8);
                }
                match read(&bytes) {
                    Ok(log) => {
                        assert_sane(&log);
                        total_damage += damage(&log.counts);
                    }
                    Err(ULogError::IncompatibleFlags { .. }) => {}
                    Err(e) => panic!("{name} trial {trial}: {e}"),
                }
            }
        }
        assert!(total_damage > 0, "no flip was ever noticed");
    }

    #[test]
    fn real_logs_with_a_garbage_block_resync() {
        let mut rng = XorShift(42);
        for name in [SITL_LOG, EVENTS_LOG] {
            let Some(clean) = real_log(name) else {
                return;
            };
            let full = read(&clean).unwrap();
            let mut bytes = clean.clone();
            let at = bytes.len() * 2 / 5;
            for b in &mut bytes[at..at + 4_000] {
                *b = rng.next().to_le_bytes()[3];
            }
            let log = read(&bytes).unwrap();
            assert_sane(&log);
            assert!(
                log.counts.skipped_bytes >= 3_000,
                "{name}: {:?}",
                log.counts
            );
            assert!(
                log.imu.len() * 100 >= full.imu.len() * 97,
                "{name}: {} of {} IMU samples",
                log.imu.len(),
                full.imu.len()
            );
        }
    }
}
