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

/// The sensor channels counted in [`ImportCounts`], by their count keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Channel {
    Imu,
    Gnss,
    Attitude,
    Baro,
}

impl Channel {
    const ALL: [Self; 4] = [Self::Imu, Self::Gnss, Self::Attitude, Self::Baro];

    fn key(self) -> &'static str {
        match self {
            Self::Imu => "imu",
            Self::Gnss => "gnss",
            Self::Attitude => "attitude",
            Self::Baro => "baro",
        }
    }

    fn index(self) -> usize {
        match self {
            Self::Imu => 0,
            Self::Gnss => 1,
            Self::Attitude => 2,
            Self::Baro => 3,
        }
    }
}

/// One column: its format character and its byte offset from the record's start.
#[derive(Debug, Clone, Copy)]
struct Col {
    ty: u8,
    offset: usize,
}

/// Where a record's boot time is.
#[derive(Debug, Clone, Copy)]
enum Clock {
    /// µs.
    Us(Col),
    /// ms.
    Ms(Col),
}

/// The EKF records velocity is read from, in the order preferred on a tie.
const VELOCITY_SOURCES: [&str; 3] = ["XKF1", "NKF1", "EKF1"];

/// A `POS` record, read: time (µs), lat, lon (deg), alt MSL and above home (m).
type PosRaw = (u64, f64, f64, f64, Option<f64>);
/// An EKF velocity sample: time (µs), NED velocity (m/s).
type VelRaw = (u64, [f64; 3]);

/// Which instance a record is.
#[derive(Debug, Clone, Copy)]
enum Instance {
    /// Named by the message (`IMU2` is 1).
    Fixed(u8),
    /// The `I` column.
    Column(Col),
}

/// The columns of a GPS record that the reader uses.
#[derive(Debug, Clone, Copy)]
struct GpsCols {
    instance: Instance,
    /// `None`: no boot-time column (the log clock is used).
    time: Option<Clock>,
    status: Col,
    lat: Col,
    lng: Col,
    alt: Col,
    spd: Option<Col>,
    gcrs: Option<Col>,
    nsats: Option<Col>,
    hdop: Option<Col>,
}

/// What the reader does with a record type, with the columns it needs.
#[derive(Debug, Clone, Copy)]
enum Role {
    Imu {
        instance: Instance,
        time: Clock,
        acc: [Col; 3],
    },
    Gps(GpsCols),
    Gpa {
        instance: Instance,
        time: Clock,
        acc: [Option<Col>; 3],
    },
    Att {
        time: Clock,
        roll: Col,
        pitch: Col,
        yaw: Col,
    },
    Baro {
        instance: Instance,
        time: Clock,
        press: Col,
    },
    Mode {
        time: Option<Clock>,
        number: Col,
    },
    Event {
        time: Option<Clock>,
        id: Col,
    },
    Arm {
        time: Option<Clock>,
        state: Col,
    },
    Origin {
        time: Option<Clock>,
        kind: Option<Col>,
        lat: Col,
        lng: Col,
        alt: Col,
    },
    Pos {
        time: Clock,
        lat: Col,
        lng: Col,
        alt: Col,
        rel: Option<Col>,
    },
    /// An EKF state record ([`VELOCITY_SOURCES`]`[source]`) of core `core` (the `C`
    /// column; none: the message is core 0's).
    EkfVel {
        source: usize,
        time: Clock,
        core: Option<Col>,
        vel: [Col; 3],
    },
    Text(Col),
    Version(Col),
    /// A sensor channel whose format lacks a column the reader needs, or cannot be
    /// decoded: its records are counted, then dropped as bad.
    Incomplete {
        channel: Channel,
        instance: Option<Instance>,
    },
    /// Framed and passed over.
    Other,
}

/// A registered format: the record length (framing) and the reader's role.
#[derive(Debug, Clone, Copy)]
struct Format {
    length: usize,
    role: Role,
}

/// A column as an FMT record declares it.
struct Column<'a> {
    name: &'a str,
    col: Col,
}

/// An FMT record, parsed.
struct FmtRecord<'a> {
    ty: u8,
    length: usize,
    name: &'a str,
    /// `None`: the format cannot be decoded (unknown character, columns and format
    /// of different lengths, or fields longer than the record).
    columns: Option<Vec<Column<'a>>>,
}

/// Why a record is dropped: which counter it goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Drop {
    /// A field that cannot be read (bad time, instance, status): `bad_records`.
    Bad,
    /// A sensor value not finite or out of range: `rejected_values`.
    Value,
}

/// Where an arming change comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ArmSource {
    Arm,
    Event,
}

/// A sparse record: its time may come from the log clock.
#[derive(Debug, Clone, Copy)]
enum EventKind {
    Mode(u32),
    Armed(bool, ArmSource),
    Origin { kind: i64, origin: LogOrigin },
}

/// A sparse record and its time (`None` until the log clock has a time).
#[derive(Debug, Clone, Copy)]
struct Event {
    time_us: Option<u64>,
    kind: EventKind,
}

/// A GPA record of the primary receiver: time and (h, v, speed) accuracies.
type Accuracy = (u64, [Option<f64>; 3]);

/// The reader's state over one pass through the bytes.
struct Parser {
    formats: Vec<Option<Format>>,
    fmt_records: u64,
    total_records: u64,
    channel_records: [u64; 4],
    channel_instances: [BTreeMap<u8, u64>; 4],
    mode_records: u64,
    armed_records: u64,
    origin_records: u64,
    accuracy_records: u64,
    pos_records: u64,
    counts: ImportCounts,
    /// The latest primary IMU / attitude / barometer time, µs.
    clock_us: Option<u64>,
    imu: Vec<ImuRecord>,
    gnss: Vec<GpsRaw>,
    accuracy: Vec<Accuracy>,
    pos: Vec<PosRaw>,
    /// Core 0's velocity samples per [`VELOCITY_SOURCES`] entry.
    velocity: [Vec<VelRaw>; 3],
    attitude: Vec<AttitudeRecord>,
    baro: Vec<BaroRecord>,
    events: Vec<Event>,
    firmware: Option<String>,
    version_firmware: Option<String>,
}

impl Parser {
    fn new() -> Self {
        Self {
            formats: vec![None; 256],
            fmt_records: 0,
            total_records: 0,
            channel_records: [0; 4],
            channel_instances: Default::default(),
            mode_records: 0,
            armed_records: 0,
            origin_records: 0,
            accuracy_records: 0,
            pos_records: 0,
            counts: ImportCounts::default(),
            clock_us: None,
            imu: Vec::new(),
            gnss: Vec::new(),
            accuracy: Vec::new(),
            pos: Vec::new(),
            velocity: Default::default(),
            attitude: Vec::new(),
            baro: Vec::new(),
            events: Vec::new(),
            firmware: None,
            version_firmware: None,
        }
    }

    /// The record length of `msg_type`, if it has a format.
    fn record_len(&self, msg_type: u8) -> Option<usize> {
        if msg_type == FMT_TYPE {
            return Some(FMT_LEN);
        }
        self.formats
            .get(usize::from(msg_type))
            .and_then(|f| f.as_ref())
            .map(|f| f.length)
    }

    /// Frame every record (module doc, "Damage") and hand it to [`Self::on_record`].
    fn scan(&mut self, bytes: &[u8]) {
        let n = bytes.len();
        let last_header = bytes.windows(2).rposition(|w| w == [HEAD1, HEAD2]);
        let mut pos = 0usize;
        let mut in_sync = true;
        while pos < n {
            let Some(msg_type) = header_at(bytes, pos) else {
                let rest = bytes.get(pos..).unwrap_or_default();
                if matches!(rest, [HEAD1] | [HEAD1, HEAD2]) {
                    self.counts.truncated = true;
                    break;
                }
                let next = bytes
                    .get(pos + 1..)
                    .and_then(|r| r.iter().position(|&b| b == HEAD1))
                    .map_or(n, |i| pos + 1 + i);
                self.skip(next - pos);
                pos = next;
                in_sync = false;
                continue;
            };
            let Some(len) = self.record_len(msg_type) else {
                if in_sync {
                    self.counts.unknown_type += 1;
                }
                self.skip(1);
                pos += 1;
                in_sync = false;
                continue;
            };
            let end = pos + len;
            if end > n {
                if last_header.is_none_or(|h| h <= pos) {
                    self.counts.truncated = true;
                    break;
                }
                self.skip(1);
                pos += 1;
                in_sync = false;
                continue;
            }
            let followed = bytes.get(end..end + 2) == Some(&[HEAD1, HEAD2][..])
                || last_header.is_none_or(|h| h < end);
            if !followed {
                self.skip(1);
                pos += 1;
                in_sync = false;
                continue;
            }
            if let Some(rec) = bytes.get(pos..end) {
                self.on_record(msg_type, rec);
            }
            pos = end;
            in_sync = true;
        }
    }

    fn skip(&mut self, n: usize) {
        self.counts.skipped_bytes += n as u64;
    }

    fn on_record(&mut self, msg_type: u8, rec: &[u8]) {
        self.total_records += 1;
        if msg_type == FMT_TYPE {
            self.on_fmt(rec);
            return;
        }
        let Some(role) = self
            .formats
            .get(usize::from(msg_type))
            .and_then(|f| f.as_ref())
            .map(|f| f.role)
        else {
            return;
        };
        match role {
            Role::Imu { .. }
            | Role::Gps(_)
            | Role::Gpa { .. }
            | Role::Att { .. }
            | Role::Baro { .. } => {
                self.on_sensor(role, rec);
            }
            Role::Mode { .. } | Role::Event { .. } | Role::Arm { .. } | Role::Origin { .. } => {
                self.on_sparse(role, rec);
            }
            Role::Pos {
                time,
                lat,
                lng,
                alt,
                rel,
            } => {
                self.pos_records += 1;
                if let Some(p) = self.keep(decode_pos(rec, time, [lat, lng, alt], rel)) {
                    self.pos.push(p);
                }
            }
            Role::EkfVel {
                source,
                time,
                core,
                vel,
            } => {
                let core0 = core.is_none_or(|c| int(rec, c) == Some(0));
                if core0
                    && let Some(v) = self.keep(decode_velocity(rec, time, vel))
                    && let Some(samples) = self.velocity.get_mut(source)
                {
                    samples.push(v);
                }
            }
            Role::Text(col) => {
                if self.firmware.is_none()
                    && let Some(t) = text(rec, col).filter(|t| is_firmware(t))
                {
                    self.firmware = Some(t);
                }
            }
            Role::Version(col) => {
                if self.version_firmware.is_none() {
                    self.version_firmware = text(rec, col).filter(|t| !t.is_empty());
                }
            }
            Role::Incomplete { channel, instance } => {
                if self.count(channel, instance, rec).is_some() || instance.is_none() {
                    self.counts.bad_records += 1;
                }
            }
            Role::Other => {}
        }
    }

    /// A sensor record: counted (every instance), decoded when it is the primary.
    fn on_sensor(&mut self, role: Role, rec: &[u8]) {
        match role {
            Role::Imu {
                instance,
                time,
                acc,
            } => {
                if self.count(Channel::Imu, Some(instance), rec) == Some(0)
                    && let Some(r) = self.keep(decode_imu(rec, time, acc))
                {
                    self.set_clock(r.time_us);
                    self.imu.push(r);
                }
            }
            Role::Gps(cols) => {
                if self.count(Channel::Gnss, Some(cols.instance), rec) == Some(0)
                    && let Some(r) = self.keep(decode_gps(rec, &cols, self.clock_us))
                {
                    self.gnss.push(r);
                }
            }
            Role::Gpa {
                instance,
                time,
                acc,
            } => {
                self.accuracy_records += 1;
                if instance_of(rec, instance) == Some(0)
                    && let Some(r) = self.keep(decode_accuracy(rec, time, acc))
                {
                    self.accuracy.push(r);
                }
            }
            Role::Att {
                time,
                roll,
                pitch,
                yaw,
            } => {
                self.count(Channel::Attitude, Some(Instance::Fixed(0)), rec);
                if let Some(r) = self.keep(decode_attitude(rec, time, [roll, pitch, yaw])) {
                    self.set_clock(r.time_us);
                    self.attitude.push(r);
                }
            }
            Role::Baro {
                instance,
                time,
                press,
            } => {
                if self.count(Channel::Baro, Some(instance), rec) == Some(0)
                    && let Some(r) = self.keep(decode_baro(rec, time, press))
                {
                    self.set_clock(r.time_us);
                    self.baro.push(r);
                }
            }
            _ => {}
        }
    }

    /// A mode, arming or origin record.
    fn on_sparse(&mut self, role: Role, rec: &[u8]) {
        match role {
            Role::Mode { time, number } => {
                self.mode_records += 1;
                let kind = int(rec, number)
                    .and_then(|v| u32::try_from(v).ok())
                    .map(EventKind::Mode)
                    .ok_or(Drop::Bad);
                self.push_event(rec, time, kind);
            }
            Role::Event { time, id } => match int(rec, id) {
                Some(ev @ (EV_ARMED | EV_DISARMED)) => {
                    self.armed_records += 1;
                    let kind = EventKind::Armed(ev == EV_ARMED, ArmSource::Event);
                    self.push_event(rec, time, Ok(kind));
                }
                Some(_) => {}
                None => self.counts.bad_records += 1,
            },
            Role::Arm { time, state } => {
                self.armed_records += 1;
                let kind = int(rec, state)
                    .map(|s| EventKind::Armed(s != 0, ArmSource::Arm))
                    .ok_or(Drop::Bad);
                self.push_event(rec, time, kind);
            }
            Role::Origin {
                time,
                kind,
                lat,
                lng,
                alt,
            } => {
                self.origin_records += 1;
                let origin = decode_origin(rec, kind, [lat, lng, alt]);
                self.push_event(rec, time, origin);
            }
            _ => {}
        }
    }

    /// Count a sensor record of `channel` (every instance) and, when its format says
    /// where, its instance; the instance, or `None` (an unreadable `I` counts as a
    /// bad record).
    fn count(&mut self, channel: Channel, instance: Option<Instance>, rec: &[u8]) -> Option<u8> {
        let i = channel.index();
        if let Some(c) = self.channel_records.get_mut(i) {
            *c += 1;
        }
        let inst = instance.map(|inst| instance_of(rec, inst));
        match (inst, self.channel_instances.get_mut(i)) {
            (Some(Some(k)), Some(map)) => *map.entry(k).or_insert(0) += 1,
            (Some(None), _) => self.counts.bad_records += 1,
            _ => {}
        }
        inst.flatten()
    }

    /// The decoded record, or `None` with the drop counted.
    fn keep<T>(&mut self, r: Result<T, Drop>) -> Option<T> {
        match r {
            Ok(v) => Some(v),
            Err(Drop::Bad) => {
                self.counts.bad_records += 1;
                None
            }
            Err(Drop::Value) => {
                self.counts.rejected_values += 1;
                None
            }
        }
    }

    /// A primary sensor time (µs): the log clock for records without a time column.
    fn set_clock(&mut self, t_us: u64) {
        if t_us == 0 {
            return;
        }
        if self.clock_us.is_none() {
            for e in self.events.iter_mut().filter(|e| e.time_us.is_none()) {
                e.time_us = Some(t_us);
            }
        }
        self.clock_us = Some(t_us);
    }

    fn push_event(&mut self, rec: &[u8], time: Option<Clock>, kind: Result<EventKind, Drop>) {
        let time_us = match time {
            Some(c) => read_time(rec, c).map(Some),
            None => Ok(self.clock_us),
        };
        if let Some((time_us, kind)) = self.keep(time_us.and_then(|t| kind.map(|k| (t, k)))) {
            self.events.push(Event { time_us, kind });
        }
    }

    fn on_fmt(&mut self, rec: &[u8]) {
        let Some(fmt) = parse_fmt(rec) else {
            self.counts.bad_records += 1;
            return;
        };
        self.fmt_records += 1;
        if fmt.ty == FMT_TYPE {
            // FMT's own layout is fixed by LogStructure.h (`struct log_Format`).
            return;
        }
        let role = role_of(fmt.name, fmt.columns.as_deref());
        if let Some(slot) = self.formats.get_mut(usize::from(fmt.ty)) {
            *slot = Some(Format {
                length: fmt.length,
                role,
            });
        }
    }

    fn finish(self, bytes: &[u8]) -> Result<ImportedLog, DataFlashError> {
        if self.fmt_records == 0 {
            return Err(no_fmt(bytes));
        }
        if self.channel_records.first().copied().unwrap_or(0) == 0 {
            return Err(DataFlashError::NoImu {
                records: self.total_records,
            });
        }
        let mut counts = self.counts;
        for ch in Channel::ALL {
            let i = ch.index();
            counts.records.insert(
                ch.key().to_owned(),
                self.channel_records.get(i).copied().unwrap_or(0),
            );
            counts.instances.insert(
                ch.key().to_owned(),
                self.channel_instances.get(i).cloned().unwrap_or_default(),
            );
        }
        for (key, n) in [
            ("mode", self.mode_records),
            ("armed", self.armed_records),
            ("origin", self.origin_records),
            ("gnss_accuracy", self.accuracy_records),
            ("global", self.pos_records),
        ] {
            counts.records.insert(key.to_owned(), n);
        }
        let bad = &mut counts.bad_records;
        let imu = in_time_order(self.imu, |r| r.time_us, true, bad);
        let gnss = in_time_order(
            with_accuracy(self.gnss, self.accuracy),
            |r| r.time_us,
            true,
            bad,
        );
        let attitude = in_time_order(self.attitude, |r| r.time_us, true, bad);
        let baro = in_time_order(self.baro, |r| r.time_us, true, bad);
        let firmware = self.firmware.or(self.version_firmware);
        let (modes, armed, origin) = split_events(self.events, firmware.as_deref(), bad);
        let pos = in_time_order(self.pos, |p| p.0, true, bad);
        let global = fuse_global(pos, self.velocity, &attitude, origin);
        Ok(ImportedLog {
            format: LogFormat::DataFlash,
            autopilot: Autopilot::ArduPilot,
            firmware,
            imu,
            gnss,
            attitude,
            baro,
            global,
            modes,
            armed,
            origin,
            counts,
        })
    }
}

/// The type byte of a record header at `pos`.
fn header_at(bytes: &[u8], pos: usize) -> Option<u8> {
    match bytes.get(pos..pos.checked_add(HEADER_LEN)?)? {
        [HEAD1, HEAD2, t] => Some(*t),
        _ => None,
    }
}

/// The error for data with no readable FMT record.
fn no_fmt(bytes: &[u8]) -> DataFlashError {
    if bytes.starts_with(&[HEAD1, HEAD2]) {
        return DataFlashError::NoFmt { len: bytes.len() };
    }
    let head_bytes = bytes.get(..8).unwrap_or(bytes);
    let head = if head_bytes.is_empty() {
        "none".to_owned()
    } else {
        head_bytes
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let sample = bytes.get(..64).unwrap_or(bytes);
    let seen = if bytes.is_empty() {
        Seen::Empty
    } else if bytes.starts_with(ULOG_MAGIC) {
        Seen::ULog
    } else if sample
        .iter()
        .all(|b| b.is_ascii_graphic() || b.is_ascii_whitespace())
    {
        Seen::Text
    } else {
        Seen::Binary
    };
    DataFlashError::NotDataFlash { seen, head }
}

/// Size in bytes of a format character's field (LogStructure.h).
fn field_size(c: u8) -> Option<usize> {
    Some(match c {
        b'b' | b'B' | b'M' => 1,
        b'h' | b'H' | b'c' | b'C' | b'g' => 2,
        b'i' | b'I' | b'f' | b'e' | b'E' | b'L' | b'n' => 4,
        b'q' | b'Q' | b'd' => 8,
        b'N' => 16,
        b'Z' | b'a' => 64,
        _ => return None,
    })
}

/// NUL-terminated ASCII text of a fixed-size field.
fn c_str(bytes: &[u8]) -> Option<&str> {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    let s = std::str::from_utf8(bytes.get(..end)?).ok()?;
    s.is_ascii().then_some(s)
}

/// Parse an FMT record (`struct log_Format`); `None` when it cannot describe a
/// record type (bad name or a length shorter than the header).
fn parse_fmt(rec: &[u8]) -> Option<FmtRecord<'_>> {
    let ty = *rec.get(3)?;
    let length = usize::from(*rec.get(4)?);
    let name = c_str(rec.get(5..9)?)?;
    let format = c_str(rec.get(9..25)?)?;
    let labels = c_str(rec.get(25..FMT_LEN)?)?;
    let name_ok = !name.is_empty() && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_');
    if !name_ok || length < HEADER_LEN {
        return None;
    }
    Some(FmtRecord {
        ty,
        length,
        name,
        columns: layout(format, labels, length),
    })
}

/// The columns of a format, or `None` when it cannot be decoded.
fn layout<'a>(format: &str, labels: &'a str, length: usize) -> Option<Vec<Column<'a>>> {
    let names: Vec<&str> = if labels.is_empty() {
        Vec::new()
    } else {
        labels.split(',').collect()
    };
    if names.len() != format.len() {
        return None;
    }
    let mut offset = HEADER_LEN;
    let mut columns = Vec::with_capacity(names.len());
    for (name, ty) in names.into_iter().zip(format.bytes()) {
        columns.push(Column {
            name,
            col: Col { ty, offset },
        });
        offset += field_size(ty)?;
    }
    (offset <= length).then_some(columns)
}

/// The role of a record type from its name and columns.
fn role_of(name: &str, columns: Option<&[Column<'_>]>) -> Role {
    let channel = match name {
        "IMU" => Some((Channel::Imu, 0)),
        "IMU2" => Some((Channel::Imu, 1)),
        "IMU3" => Some((Channel::Imu, 2)),
        "GPS" => Some((Channel::Gnss, 0)),
        "GPS2" => Some((Channel::Gnss, 1)),
        "ATT" => Some((Channel::Attitude, 0)),
        "BARO" => Some((Channel::Baro, 0)),
        "BAR2" => Some((Channel::Baro, 1)),
        "BAR3" => Some((Channel::Baro, 2)),
        _ => None,
    };
    let Some(cols) = columns else {
        return match channel {
            Some((channel, _)) => Role::Incomplete {
                channel,
                instance: None,
            },
            None => Role::Other,
        };
    };
    let find = |label: &str| cols.iter().find(|c| c.name == label).map(|c| c.col);
    let instance = |fixed: u8| match find("I") {
        Some(c) if is_integer(c.ty) => Instance::Column(c),
        _ => Instance::Fixed(fixed),
    };
    let time = clock_of(&find);
    let role = match (name, channel) {
        (_, Some((Channel::Imu, fixed))) => time
            .zip(find("AccX").zip(find("AccY")).zip(find("AccZ")))
            .map(|(time, ((x, y), z))| Role::Imu {
                instance: instance(fixed),
                time,
                acc: [x, y, z],
            }),
        (_, Some((Channel::Gnss, fixed))) => gps_cols(&find, instance(fixed)).map(Role::Gps),
        (_, Some((Channel::Attitude, _))) => time
            .zip(find("Roll").zip(find("Pitch")).zip(find("Yaw")))
            .map(|(time, ((roll, pitch), yaw))| Role::Att {
                time,
                roll,
                pitch,
                yaw,
            }),
        (_, Some((Channel::Baro, fixed))) => {
            time.zip(find("Press")).map(|(time, press)| Role::Baro {
                instance: instance(fixed),
                time,
                press,
            })
        }
        ("GPA" | "GPA2", None) => time.map(|time| Role::Gpa {
            instance: instance(u8::from(name == "GPA2")),
            time,
            acc: [find("HAcc"), find("VAcc"), find("SAcc")],
        }),
        ("MODE", None) => find("ModeNum")
            .or_else(|| find("Mode"))
            .map(|number| Role::Mode { time, number }),
        ("EV", None) => find("Id").map(|id| Role::Event { time, id }),
        ("ARM", None) => find("ArmState").map(|state| Role::Arm { time, state }),
        ("ORGN", None) => find("Lat")
            .zip(find("Lng"))
            .zip(find("Alt"))
            .map(|((lat, lng), alt)| Role::Origin {
                time,
                kind: find("Type"),
                lat,
                lng,
                alt,
            }),
        ("POS", None) => time.zip(find("Lat").zip(find("Lng")).zip(find("Alt"))).map(
            |(time, ((lat, lng), alt))| Role::Pos {
                time,
                lat,
                lng,
                alt,
                rel: find("RelHomeAlt")
                    .or_else(|| find("RelAlt"))
                    .or_else(|| find("RelOriginAlt")),
            },
        ),
        ("XKF1" | "NKF1" | "EKF1", None) => time
            .zip(find("VN").zip(find("VE")).zip(find("VD")))
            .map(|(time, ((n, e), d))| Role::EkfVel {
                source: VELOCITY_SOURCES
                    .iter()
                    .position(|s| *s == name)
                    .unwrap_or(0),
                time,
                core: find("C").filter(|c| is_integer(c.ty)),
                vel: [n, e, d],
            }),
        ("MSG", None) => find("Message").map(Role::Text),
        ("VER", None) => find("FWS").map(Role::Version),
        _ => Some(Role::Other),
    };
    match (role, channel) {
        (Some(r), _) => r,
        (None, Some((channel, fixed))) => Role::Incomplete {
            channel,
            instance: Some(instance(fixed)),
        },
        (None, None) => Role::Other,
    }
}

/// The boot-time column: `TimeUS`, else `TimeMS`.
fn clock_of(find: &impl Fn(&str) -> Option<Col>) -> Option<Clock> {
    find("TimeUS")
        .map(Clock::Us)
        .or_else(|| find("TimeMS").map(Clock::Ms))
}

/// The columns of a GPS record. ArduPilot ≤ 3.3 logs the GPS time of week in
/// `TimeMS` (beside `Week`) and the boot time in `T` (ms).
fn gps_cols(find: &impl Fn(&str) -> Option<Col>, instance: Instance) -> Option<GpsCols> {
    let week = find("Week").or_else(|| find("GWk"));
    let time = match (find("TimeUS"), find("T"), find("TimeMS")) {
        (Some(us), _, _) => Some(Clock::Us(us)),
        (None, Some(t), _) => Some(Clock::Ms(t)),
        (None, None, Some(ms)) if week.is_none() => Some(Clock::Ms(ms)),
        _ => None,
    };
    Some(GpsCols {
        instance,
        time,
        status: find("Status")?,
        lat: find("Lat")?,
        lng: find("Lng")?,
        alt: find("Alt")?,
        spd: find("Spd"),
        gcrs: find("GCrs"),
        nsats: find("NSats"),
        hdop: find("HDop"),
    })
}

fn is_integer(ty: u8) -> bool {
    matches!(
        ty,
        b'b' | b'B' | b'M' | b'h' | b'H' | b'i' | b'I' | b'q' | b'Q'
    )
}

/// `N` bytes at `offset`.
fn le<const N: usize>(rec: &[u8], offset: usize) -> Option<[u8; N]> {
    rec.get(offset..offset.checked_add(N)?)?.try_into().ok()
}

/// An integer field, unscaled; `None` for other types.
fn int(rec: &[u8], col: Col) -> Option<i64> {
    let o = col.offset;
    Some(match col.ty {
        b'b' => i64::from(i8::from_le_bytes(le(rec, o)?)),
        b'B' | b'M' => i64::from(u8::from_le_bytes(le(rec, o)?)),
        b'h' => i64::from(i16::from_le_bytes(le(rec, o)?)),
        b'H' => i64::from(u16::from_le_bytes(le(rec, o)?)),
        b'i' => i64::from(i32::from_le_bytes(le(rec, o)?)),
        b'I' => i64::from(u32::from_le_bytes(le(rec, o)?)),
        b'q' => i64::from_le_bytes(le(rec, o)?),
        b'Q' => i64::try_from(u64::from_le_bytes(le(rec, o)?)).ok()?,
        _ => return None,
    })
}

/// A numeric field with its format's scale (module doc table); `None` for text and
/// arrays.
fn num(rec: &[u8], col: Col) -> Option<f64> {
    let o = col.offset;
    Some(match col.ty {
        b'f' => f64::from(f32::from_le_bytes(le(rec, o)?)),
        b'd' => f64::from_le_bytes(le(rec, o)?),
        b'g' => f16_to_f64(u16::from_le_bytes(le(rec, o)?)),
        b'c' => f64::from(i16::from_le_bytes(le(rec, o)?)) * 0.01,
        b'C' => f64::from(u16::from_le_bytes(le(rec, o)?)) * 0.01,
        b'e' => f64::from(i32::from_le_bytes(le(rec, o)?)) * 0.01,
        b'E' => f64::from(u32::from_le_bytes(le(rec, o)?)) * 0.01,
        b'L' => f64::from(i32::from_le_bytes(le(rec, o)?)) * 1e-7,
        b'q' => i64::from_le_bytes(le(rec, o)?) as f64,
        b'Q' => u64::from_le_bytes(le(rec, o)?) as f64,
        _ => int(rec, col)? as f64,
    })
}

/// A text field (`n`, `N`, `Z`), trimmed.
fn text(rec: &[u8], col: Col) -> Option<String> {
    let len = match col.ty {
        b'n' | b'N' | b'Z' => field_size(col.ty)?,
        _ => return None,
    };
    let raw = rec.get(col.offset..col.offset.checked_add(len)?)?;
    let end = raw.iter().position(|&b| b == 0).unwrap_or(raw.len());
    let s = String::from_utf8_lossy(raw.get(..end)?);
    Some(s.trim().to_owned())
}

/// IEEE 754 binary16 → f64.
fn f16_to_f64(bits: u16) -> f64 {
    let sign = if bits & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = i32::from((bits >> 10) & 0x1f);
    let mant = f64::from(bits & 0x3ff);
    let mag = match exp {
        0 => mant * 2f64.powi(-24),
        31 if mant == 0.0 => f64::INFINITY,
        31 => f64::NAN,
        e => (1.0 + mant / 1024.0) * 2f64.powi(e - 15),
    };
    sign * mag
}

fn instance_of(rec: &[u8], instance: Instance) -> Option<u8> {
    match instance {
        Instance::Fixed(i) => Some(i),
        Instance::Column(c) => int(rec, c).and_then(|v| u8::try_from(v).ok()),
    }
}

/// A record's boot time, µs.
fn read_time(rec: &[u8], clock: Clock) -> Result<u64, Drop> {
    let (col, scale) = match clock {
        Clock::Us(c) => (c, 1),
        Clock::Ms(c) => (c, 1000),
    };
    int(rec, col)
        .and_then(|v| u64::try_from(v).ok())
        .and_then(|v| v.checked_mul(scale))
        .ok_or(Drop::Bad)
}

/// A numeric field that must be finite and within `lo..=hi`.
fn value(rec: &[u8], col: Col, lo: f64, hi: f64) -> Result<f64, Drop> {
    let v = num(rec, col).ok_or(Drop::Bad)?;
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(Drop::Value)
    }
}

/// An optional numeric field: absent column → `None`, present → checked as [`value`].
fn opt_value(rec: &[u8], col: Option<Col>, lo: f64, hi: f64) -> Result<Option<f64>, Drop> {
    col.map(|c| value(rec, c, lo, hi)).transpose()
}

fn decode_imu(rec: &[u8], time: Clock, acc: [Col; 3]) -> Result<ImuRecord, Drop> {
    let time_us = read_time(rec, time)?;
    let [x, y, z] = acc.map(|c| value(rec, c, -MAX_ACCEL_M_S2, MAX_ACCEL_M_S2));
    Ok(ImuRecord {
        source: ImuSource::FlightLog,
        time_us,
        specific_force_frd_m_s2: [x?, y?, z?],
    })
}

/// AP_GPS `GPS_Status` → [`FixType`].
fn fix_type(status: i64) -> Option<FixType> {
    Some(match status {
        0 => FixType::NoGps,
        1 => FixType::NoFix,
        2 => FixType::Fix2d,
        3 => FixType::Fix3d,
        4 => FixType::Dgps,
        5 => FixType::RtkFloat,
        6 => FixType::RtkFixed,
        _ => return None,
    })
}

fn decode_gps(rec: &[u8], g: &GpsCols, clock_us: Option<u64>) -> Result<GpsRaw, Drop> {
    let time_us = match g.time {
        Some(c) => read_time(rec, c)?,
        None => clock_us.ok_or(Drop::Bad)?,
    };
    let fix = fix_type(int(rec, g.status).ok_or(Drop::Bad)?).ok_or(Drop::Value)?;
    let lat = value(rec, g.lat, -90.0, 90.0)?;
    let lon = value(rec, g.lng, -180.0, 180.0)?;
    let alt = value(rec, g.alt, -MAX_ALT_M, MAX_ALT_M)?;
    let speed = opt_value(rec, g.spd, 0.0, MAX_SPEED_M_S)?;
    let course = opt_value(rec, g.gcrs, -360.0, 720.0)?.map(|c| c.rem_euclid(360.0));
    let hdop = opt_value(rec, g.hdop, 0.0, f64::MAX)?;
    let sats = match g.nsats {
        Some(c) => Some(
            int(rec, c)
                .and_then(|v| u8::try_from(v).ok())
                .ok_or(Drop::Value)?,
        ),
        None => None,
    };
    let mut fix_raw = GpsRaw::position(time_us, lat, lon, alt, fix, sats);
    fix_raw.hdop = hdop;
    fix_raw.ground_speed_m_s = speed;
    fix_raw.course_deg = course;
    Ok(fix_raw)
}

/// A GPA record: accuracies (m, m, m/s); AP_GPS logs 0 for "not reported".
fn decode_accuracy(rec: &[u8], time: Clock, acc: [Option<Col>; 3]) -> Result<Accuracy, Drop> {
    let time_us = read_time(rec, time)?;
    let [h, v, s] = acc.map(|c| opt_value(rec, c, 0.0, f64::MAX));
    let nonzero = |a: Option<f64>| a.filter(|&a| a > 0.0);
    Ok((time_us, [nonzero(h?), nonzero(v?), nonzero(s?)]))
}

fn decode_attitude(rec: &[u8], time: Clock, rpy: [Col; 3]) -> Result<AttitudeRecord, Drop> {
    let time_us = read_time(rec, time)?;
    let [roll, pitch, yaw] = rpy;
    let roll = value(rec, roll, -180.0, 180.0)?;
    let pitch = value(rec, pitch, -90.0, 90.0)?;
    let yaw = value(rec, yaw, -360.0, 360.0)?;
    let yaw = yaw.rem_euclid(360.0);
    let yaw = if yaw > 180.0 { yaw - 360.0 } else { yaw };
    Ok(AttitudeRecord {
        time_us,
        roll_rad: roll.to_radians(),
        pitch_rad: pitch.to_radians(),
        yaw_rad: yaw.to_radians(),
    })
}

fn decode_baro(rec: &[u8], time: Clock, press: Col) -> Result<BaroRecord, Drop> {
    let time_us = read_time(rec, time)?;
    let (lo, hi) = PRESSURE_RANGE_PA;
    let pa = value(rec, press, lo, hi)?;
    Ok(BaroRecord {
        time_us,
        pressure_hpa: pa / 100.0,
    })
}

/// An ORGN record (its time is filled in by the caller).
fn decode_origin(rec: &[u8], kind: Option<Col>, lla: [Col; 3]) -> Result<EventKind, Drop> {
    let kind = match kind {
        Some(c) => int(rec, c).ok_or(Drop::Bad)?,
        None => 0,
    };
    let [lat, lng, alt] = lla;
    Ok(EventKind::Origin {
        kind,
        origin: LogOrigin {
            time_us: 0,
            lat_deg: value(rec, lat, -90.0, 90.0)?,
            lon_deg: value(rec, lng, -180.0, 180.0)?,
            alt_msl_m: value(rec, alt, -MAX_ALT_M, MAX_ALT_M)?,
        },
    })
}

/// A `POS` record: position (deg, deg, m MSL) and altitude above home (m).
fn decode_pos(rec: &[u8], time: Clock, lla: [Col; 3], rel: Option<Col>) -> Result<PosRaw, Drop> {
    let time_us = read_time(rec, time)?;
    let [lat, lng, alt] = lla;
    Ok((
        time_us,
        value(rec, lat, -90.0, 90.0)?,
        value(rec, lng, -180.0, 180.0)?,
        value(rec, alt, -MAX_ALT_M, MAX_ALT_M)?,
        opt_value(rec, rel, -MAX_ALT_M, MAX_ALT_M)?,
    ))
}

/// An EKF record's NED velocity (m/s).
fn decode_velocity(rec: &[u8], time: Clock, vel: [Col; 3]) -> Result<VelRaw, Drop> {
    let time_us = read_time(rec, time)?;
    let [n, e, d] = vel.map(|c| value(rec, c, -MAX_SPEED_M_S, MAX_SPEED_M_S));
    Ok((time_us, [n?, e?, d?]))
}

/// The `POS` records (in time order) as the autopilot's estimate: velocity from the
/// EKF source with the most samples (ties: [`VELOCITY_SOURCES`] order), heading from
/// the attitude, each the nearest in time within 1 s (module doc).
fn fuse_global(
    pos: Vec<PosRaw>,
    velocity: [Vec<VelRaw>; 3],
    attitude: &[AttitudeRecord],
    origin: Option<LogOrigin>,
) -> Vec<GlobalRecord> {
    let mut best: Vec<VelRaw> = Vec::new();
    for v in velocity {
        if v.len() > best.len() {
            best = v;
        }
    }
    best.sort_by_key(|v| v.0);
    pos.into_iter()
        .map(|(time_us, lat_deg, lon_deg, alt_msl_m, rel)| {
            // No velocity within reach: 0, the position is what the record is for.
            let [vn, ve, vd] = nearest(&best, time_us, |v| v.0).map_or([0.0; 3], |v| v.1);
            let heading_deg = nearest(attitude, time_us, |a| a.time_us)
                .map(|a| a.yaw_rad.to_degrees().rem_euclid(360.0));
            GlobalRecord {
                time_us,
                position: GlobalPosition {
                    time_boot_ms: boot_ms(time_us),
                    lat_deg,
                    lon_deg,
                    alt_msl_m,
                    relative_alt_m: rel
                        .unwrap_or_else(|| origin.map_or(0.0, |o| alt_msl_m - o.alt_msl_m)),
                    vn_m_s: vn,
                    ve_m_s: ve,
                    vd_m_s: vd,
                    heading_deg,
                },
            }
        })
        .collect()
}

/// A `MSG` text naming the firmware ("ArduCopter V3.3-dev (78b42024)",
/// "APM:Copter V3.4.4-rc1", "ArduPlane V3.1.2beta1").
fn is_firmware(s: &str) -> bool {
    let vehicle = [
        "Copter", "Plane", "Rover", "Sub", "Tracker", "Blimp", "Heli",
    ]
    .iter()
    .any(|v| s.contains(v));
    let version = s.split_whitespace().any(|w| {
        w.strip_prefix('V')
            .is_some_and(|r| r.starts_with(|c: char| c.is_ascii_digit()))
    });
    vehicle && version
}

/// The mode-name table for the firmware.
fn mode_name(firmware: Option<&str>, number: u32) -> &'static str {
    match firmware {
        Some(f) if f.contains("Plane") => plane_mode_name(number),
        Some(f) if f.contains("Copter") || f.contains("Heli") => copter_mode_name(number),
        _ => None,
    }
    .unwrap_or("")
}

/// ArduCopter `Mode::Number` (`ArduCopter/mode.h`).
fn copter_mode_name(n: u32) -> Option<&'static str> {
    Some(match n {
        0 => "STABILIZE",
        1 => "ACRO",
        2 => "ALT_HOLD",
        3 => "AUTO",
        4 => "GUIDED",
        5 => "LOITER",
        6 => "RTL",
        7 => "CIRCLE",
        9 => "LAND",
        11 => "DRIFT",
        13 => "SPORT",
        14 => "FLIP",
        15 => "AUTOTUNE",
        16 => "POSHOLD",
        17 => "BRAKE",
        18 => "THROW",
        19 => "AVOID_ADSB",
        20 => "GUIDED_NOGPS",
        21 => "SMART_RTL",
        22 => "FLOWHOLD",
        23 => "FOLLOW",
        24 => "ZIGZAG",
        25 => "SYSTEMID",
        26 => "AUTOROTATE",
        27 => "AUTO_RTL",
        28 => "TURTLE",
        _ => return None,
    })
}

/// ArduPlane `Mode::Number` (`ArduPlane/mode.h`).
fn plane_mode_name(n: u32) -> Option<&'static str> {
    Some(match n {
        0 => "MANUAL",
        1 => "CIRCLE",
        2 => "STABILIZE",
        3 => "TRAINING",
        4 => "ACRO",
        5 => "FLY_BY_WIRE_A",
        6 => "FLY_BY_WIRE_B",
        7 => "CRUISE",
        8 => "AUTOTUNE",
        10 => "AUTO",
        11 => "RTL",
        12 => "LOITER",
        13 => "TAKEOFF",
        14 => "AVOID_ADSB",
        15 => "GUIDED",
        16 => "INITIALISING",
        17 => "QSTABILIZE",
        18 => "QHOVER",
        19 => "QLOITER",
        20 => "QLAND",
        21 => "QRTL",
        22 => "QAUTOTUNE",
        23 => "QACRO",
        24 => "THERMAL",
        25 => "LOITER_ALT_QLAND",
        26 => "AUTOLAND",
        _ => return None,
    })
}

/// The GNSS fixes with the accuracies of the GPA record of the same time.
fn with_accuracy(mut gnss: Vec<GpsRaw>, mut accuracy: Vec<Accuracy>) -> Vec<GpsRaw> {
    accuracy.sort_by_key(|a| a.0);
    for fix in &mut gnss {
        if let Ok(i) = accuracy.binary_search_by_key(&fix.time_us, |a| a.0)
            && let Some((_, [h, v, s])) = accuracy.get(i)
        {
            fix.h_acc_m = *h;
            fix.v_acc_m = *v;
            fix.vel_acc_m_s = *s;
        }
    }
    gnss
}

/// The records in file order less those with time 0, going backwards, or (when
/// `check_jumps`) a lone jump ahead that the next record contradicts; each dropped
/// one counted in `bad`. The result is stably sorted by time.
fn in_time_order<T>(
    items: Vec<T>,
    time: impl Fn(&T) -> u64,
    check_jumps: bool,
    bad: &mut u64,
) -> Vec<T> {
    let times: Vec<u64> = items.iter().map(&time).collect();
    let mut out = Vec::with_capacity(items.len());
    let mut last: Option<u64> = None;
    for (i, item) in items.into_iter().enumerate() {
        let t = times.get(i).copied().unwrap_or(0);
        let next = times.get(i + 1).copied();
        let lone_jump = check_jumps
            && last.is_some_and(|l| t.saturating_sub(l) > TIME_JUMP_CHECK_US)
            && next.is_some_and(|n| n < t);
        if t == 0 || last.is_some_and(|l| t < l) || lone_jump {
            *bad += 1;
            continue;
        }
        last = Some(t);
        out.push(item);
    }
    out.sort_by_key(|r| time(r));
    out
}

/// Modes, arming changes (from `ARM` when the log has it, else `EV`) and the origin.
fn split_events(
    events: Vec<Event>,
    firmware: Option<&str>,
    bad: &mut u64,
) -> (Vec<ModeChange>, Vec<ArmedChange>, Option<LogOrigin>) {
    let mut modes = Vec::new();
    let mut from_arm = Vec::new();
    let mut from_ev = Vec::new();
    let mut ekf_origin = None;
    let mut home = None;
    for e in events {
        let Some(time_us) = e.time_us.filter(|&t| t > 0) else {
            *bad += 1;
            continue;
        };
        match e.kind {
            EventKind::Mode(custom_mode) => modes.push(ModeChange {
                time_us,
                custom_mode,
                name: mode_name(firmware, custom_mode).to_owned(),
            }),
            EventKind::Armed(armed, ArmSource::Arm) => {
                from_arm.push(ArmedChange { time_us, armed })
            }
            EventKind::Armed(armed, ArmSource::Event) => {
                from_ev.push(ArmedChange { time_us, armed })
            }
            EventKind::Origin { kind, origin } => {
                let slot = if kind == 0 {
                    &mut ekf_origin
                } else {
                    &mut home
                };
                if slot.is_none() {
                    *slot = Some(LogOrigin { time_us, ..origin });
                }
            }
        }
    }
    let armed = if from_arm.is_empty() {
        from_ev
    } else {
        from_arm
    };
    let modes = in_time_order(modes, |m| m.time_us, false, bad);
    let armed = in_time_order(armed, |a| a.time_us, false, bad);
    (modes, armed, ekf_origin.or(home))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::{Path, PathBuf};

    // ---- a small DataFlash encoder for synthetic logs ----

    /// A field value for the encoder: a number (scaled per its format character) or
    /// a text.
    #[derive(Clone, Copy)]
    enum V {
        N(f64),
        S(&'static str),
    }

    fn put_text(out: &mut Vec<u8>, s: &str, len: usize) {
        let mut b = s.as_bytes().to_vec();
        b.resize(len, 0);
        out.extend_from_slice(&b);
    }

    fn encode(out: &mut Vec<u8>, ty: u8, v: V) {
        match (ty, v) {
            (b'b', V::N(x)) => out.extend((x as i8).to_le_bytes()),
            (b'B' | b'M', V::N(x)) => out.extend((x as u8).to_le_bytes()),
            (b'h', V::N(x)) => out.extend((x as i16).to_le_bytes()),
            (b'H', V::N(x)) => out.extend((x as u16).to_le_bytes()),
            (b'i', V::N(x)) => out.extend((x as i32).to_le_bytes()),
            (b'I', V::N(x)) => out.extend((x as u32).to_le_bytes()),
            (b'q', V::N(x)) => out.extend((x as i64).to_le_bytes()),
            (b'Q', V::N(x)) => out.extend((x as u64).to_le_bytes()),
            (b'f', V::N(x)) => out.extend((x as f32).to_le_bytes()),
            (b'd', V::N(x)) => out.extend(x.to_le_bytes()),
            (b'c', V::N(x)) => out.extend(((x * 100.0).round() as i16).to_le_bytes()),
            (b'C', V::N(x)) => out.extend(((x * 100.0).round() as u16).to_le_bytes()),
            (b'e', V::N(x)) => out.extend(((x * 100.0).round() as i32).to_le_bytes()),
            (b'E', V::N(x)) => out.extend(((x * 100.0).round() as u32).to_le_bytes()),
            (b'L', V::N(x)) => out.extend(((x * 1e7).round() as i32).to_le_bytes()),
            (b'n' | b'N' | b'Z', V::S(s)) => put_text(out, s, field_size(ty).unwrap()),
            _ => panic!("encoder: {} cannot hold that value", ty as char),
        }
    }

    /// A synthetic log under construction, with its record boundaries.
    #[derive(Default)]
    struct Log {
        bytes: Vec<u8>,
        formats: BTreeMap<u8, &'static str>,
        starts: Vec<usize>,
    }

    impl Log {
        fn new() -> Self {
            let mut log = Self::default();
            log.fmt_raw(
                FMT_TYPE,
                FMT_LEN as u8,
                "FMT",
                "BBnNZ",
                "Type,Length,Name,Format,Columns",
            );
            log
        }

        fn fmt_raw(&mut self, ty: u8, length: u8, name: &str, format: &str, labels: &str) {
            self.starts.push(self.bytes.len());
            self.bytes.extend([HEAD1, HEAD2, FMT_TYPE, ty, length]);
            put_text(&mut self.bytes, name, 4);
            put_text(&mut self.bytes, format, 16);
            put_text(&mut self.bytes, labels, 64);
        }

        fn fmt(&mut self, ty: u8, name: &str, format: &'static str, labels: &str) {
            let len = HEADER_LEN
                + format
                    .bytes()
                    .map(|c| field_size(c).unwrap())
                    .sum::<usize>();
            self.fmt_raw(ty, len as u8, name, format, labels);
            self.formats.insert(ty, format);
        }

        fn rec(&mut self, ty: u8, values: &[V]) {
            let format = self.formats[&ty];
            assert_eq!(format.len(), values.len(), "type {ty}");
            self.starts.push(self.bytes.len());
            self.bytes.extend([HEAD1, HEAD2, ty]);
            for (c, v) in format.bytes().zip(values) {
                encode(&mut self.bytes, c, *v);
            }
        }

        /// Bytes that are no record (a header of a type with no format + payload).
        fn unknown(&mut self, payload_len: usize) {
            self.starts.push(self.bytes.len());
            self.bytes.extend([HEAD1, HEAD2, 250]);
            self.bytes.extend(std::iter::repeat_n(0x11, payload_len));
        }
    }

    use V::{N, S};

    const IMU: u8 = 200;
    const GPS: u8 = 201;
    const GPA: u8 = 202;
    const ATT: u8 = 203;
    const BARO: u8 = 204;
    const MODE: u8 = 205;
    const ARM: u8 = 206;
    const ORGN: u8 = 207;
    const MSG: u8 = 208;
    const EV: u8 = 209;

    /// Samples per channel in the synthetic logs.
    const K: usize = 50;

    fn t_us(k: usize) -> f64 {
        1_000_000.0 + k as f64 * 20_000.0
    }

    /// A current-style log (one message per sensor with an `I` column): 3 IMUs,
    /// 2 GNSS, 2 barometers, with `damage` adding an unknown-type record, a NaN
    /// sample, a time-0 sample and an attitude going backwards.
    fn modern_log(damage: bool) -> Log {
        let mut log = Log::new();
        log.fmt(210, "UNIT", "QbZ", "TimeUS,Id,Label");
        log.fmt(211, "MULT", "Qbd", "TimeUS,Id,Mult");
        log.fmt(212, "FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds");
        log.rec(210, &[N(0.0), N(115.0), S("m/s/s")]);
        log.rec(211, &[N(0.0), N(66.0), N(1e-3)]);
        log.fmt(
            IMU,
            "IMU",
            "QBffffff",
            "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
        );
        log.fmt(
            GPS,
            "GPS",
            "QBBBcLLeff",
            "TimeUS,I,Status,NSats,HDop,Lat,Lng,Alt,Spd,GCrs",
        );
        log.fmt(GPA, "GPA", "QBCCC", "TimeUS,I,HAcc,VAcc,SAcc");
        log.fmt(ATT, "ATT", "QccC", "TimeUS,Roll,Pitch,Yaw");
        log.fmt(BARO, "BARO", "QBf", "TimeUS,I,Press");
        log.fmt(MODE, "MODE", "QMBB", "TimeUS,Mode,ModeNum,Rsn");
        log.fmt(
            ARM,
            "ARM",
            "QBIBB",
            "TimeUS,ArmState,ArmChecks,Forced,Method",
        );
        log.fmt(ORGN, "ORGN", "QBLLe", "TimeUS,Type,Lat,Lng,Alt");
        log.fmt(MSG, "MSG", "QZ", "TimeUS,Message");
        log.fmt(EV, "EV", "QB", "TimeUS,Id");
        log.rec(
            212,
            &[N(0.0), N(f64::from(IMU)), S("s#EEEooo"), S("F-000000")],
        );
        log.rec(MSG, &[N(500_000.0), S("ArduCopter V4.5.0 (deadbeef)")]);
        for k in 0..K {
            let t = t_us(k);
            for i in 0..3 {
                let az = -9.81 - f64::from(i) * 0.01;
                log.rec(
                    IMU,
                    &[
                        N(t),
                        N(f64::from(i)),
                        N(0.0),
                        N(0.0),
                        N(0.0),
                        N(0.1),
                        N(-0.2),
                        N(az),
                    ],
                );
            }
            if k % 5 == 0 {
                for i in 0..2 {
                    let lat = 47.5 + f64::from(i);
                    log.rec(
                        GPS,
                        &[
                            N(t),
                            N(f64::from(i)),
                            N(3.0),
                            N(12.0),
                            N(0.9),
                            N(lat),
                            N(8.25),
                            N(450.5),
                            N(3.5),
                            N(90.0),
                        ],
                    );
                    log.rec(GPA, &[N(t), N(f64::from(i)), N(0.5), N(0.8), N(0.2)]);
                }
            }
            log.rec(ATT, &[N(t), N(1.5), N(-2.0), N(350.0)]);
            for i in 0..2 {
                log.rec(BARO, &[N(t), N(f64::from(i)), N(101_325.0)]);
            }
            if k == 10 {
                log.rec(MODE, &[N(t), N(5.0), N(5.0), N(1.0)]);
                log.rec(ORGN, &[N(t), N(0.0), N(47.5), N(8.25), N(440.0)]);
            }
            if k == 20 {
                log.rec(ARM, &[N(t), N(1.0), N(0.0), N(0.0), N(1.0)]);
                log.rec(EV, &[N(t), N(10.0)]);
            }
            if damage && k == 25 {
                log.unknown(7);
            }
            if damage && k == 30 {
                log.rec(
                    IMU,
                    &[
                        N(t + 1.0),
                        N(0.0),
                        N(0.0),
                        N(0.0),
                        N(0.0),
                        N(f64::NAN),
                        N(0.0),
                        N(-9.8),
                    ],
                );
                log.rec(
                    IMU,
                    &[
                        N(0.0),
                        N(0.0),
                        N(0.0),
                        N(0.0),
                        N(0.0),
                        N(0.0),
                        N(0.0),
                        N(-9.8),
                    ],
                );
                log.rec(ATT, &[N(t - 500_000.0), N(0.0), N(0.0), N(0.0)]);
            }
        }
        log
    }

    #[test]
    fn synthetic_multi_instance_log() {
        let log = modern_log(true);
        assert!(looks_like(&log.bytes));
        let r = read(&log.bytes).unwrap();
        let c = &r.counts;
        assert_eq!(c.records["imu"], 3 * K as u64 + 2);
        assert_eq!(
            c.instances["imu"],
            BTreeMap::from([(0, K as u64 + 2), (1, K as u64), (2, K as u64)])
        );
        assert_eq!(c.records["gnss"], 2 * (K as u64 / 5));
        assert_eq!(
            c.instances["gnss"],
            BTreeMap::from([(0, K as u64 / 5), (1, K as u64 / 5)])
        );
        assert_eq!(c.records["baro"], 2 * K as u64);
        assert_eq!(c.records["attitude"], K as u64 + 1);
        assert_eq!((c.unknown_type, c.skipped_bytes), (1, 10));
        assert_eq!(
            (c.rejected_values, c.bad_records, c.truncated),
            (1, 2, false)
        );

        assert_eq!(r.format, LogFormat::DataFlash);
        assert_eq!(r.firmware.as_deref(), Some("ArduCopter V4.5.0 (deadbeef)"));
        assert_eq!(r.imu.len(), K);
        assert_eq!(r.attitude.len(), K);
        assert_eq!(r.baro.len(), K);
        assert_eq!(r.gnss.len(), K / 5);
        let imu = r.imu[3];
        assert_eq!(imu.source, ImuSource::FlightLog);
        assert_eq!(imu.time_us, t_us(3) as u64);
        let f = imu.specific_force_frd_m_s2;
        assert!(
            (f[0] - 0.1).abs() < 1e-6 && (f[1] + 0.2).abs() < 1e-6 && (f[2] + 9.81).abs() < 1e-6
        );
        assert!(r.imu.windows(2).all(|w| w[0].time_us <= w[1].time_us));

        let g = r.gnss[1];
        assert_eq!(g.time_us, t_us(5) as u64);
        assert!((g.lat_deg - 47.5).abs() < 1e-9 && (g.lon_deg - 8.25).abs() < 1e-9);
        assert!((g.alt_msl_m - 450.5).abs() < 1e-9);
        assert_eq!(g.fix_type, FixType::Fix3d);
        assert_eq!(g.satellites_visible, Some(12));
        assert!((g.hdop.unwrap() - 0.9).abs() < 1e-9);
        assert!((g.ground_speed_m_s.unwrap() - 3.5).abs() < 1e-6);
        assert!((g.course_deg.unwrap() - 90.0).abs() < 1e-6);
        assert!((g.h_acc_m.unwrap() - 0.5).abs() < 1e-9);
        assert!((g.v_acc_m.unwrap() - 0.8).abs() < 1e-9);
        assert!((g.vel_acc_m_s.unwrap() - 0.2).abs() < 1e-9);

        let a = r.attitude[0];
        assert!((a.roll_rad - 1.5f64.to_radians()).abs() < 1e-9);
        assert!((a.pitch_rad + 2.0f64.to_radians()).abs() < 1e-9);
        assert!(
            (a.yaw_rad + 10.0f64.to_radians()).abs() < 1e-9,
            "350° is −10°"
        );
        assert!((r.baro[0].pressure_hpa - 1013.25).abs() < 1e-9);

        assert_eq!(r.modes.len(), 1);
        assert_eq!(
            (r.modes[0].custom_mode, r.modes[0].name.as_str()),
            (5, "LOITER")
        );
        assert_eq!(
            r.armed,
            vec![ArmedChange {
                time_us: t_us(20) as u64,
                armed: true
            }]
        );
        let o = r.origin.unwrap();
        assert_eq!(o.time_us, t_us(10) as u64);
        assert!((o.lat_deg - 47.5).abs() < 1e-9 && (o.alt_msl_m - 440.0).abs() < 1e-9);
    }

    #[test]
    fn synthetic_old_style_log() {
        // ArduPilot ≤ 3.3: instances by name, TimeMS, GPS boot time in `T`, untimed
        // MODE and EV.
        let mut log = Log::new();
        log.fmt(1, "ATT", "IccC", "TimeMS,Roll,Pitch,Yaw");
        log.fmt(3, "MODE", "Mh", "Mode,ThrCrs");
        log.fmt(13, "EV", "B", "Id");
        log.fmt(
            130,
            "GPS",
            "BIHBcLLeeEefI",
            "Status,TimeMS,Week,NSats,HDop,Lat,Lng,RelAlt,Alt,Spd,GCrs,VZ,T",
        );
        log.fmt(
            131,
            "IMU",
            "Iffffff",
            "TimeMS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
        );
        log.fmt(132, "MSG", "Z", "Message");
        log.fmt(
            135,
            "IMU2",
            "Iffffff",
            "TimeMS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
        );
        log.fmt(
            149,
            "IMU3",
            "Iffffff",
            "TimeMS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
        );
        log.fmt(136, "BARO", "Iffc", "TimeMS,Alt,Press,Temp");
        log.rec(132, &[S("ArduPlane V3.1.2beta1 (834f90e8)")]);
        log.rec(3, &[N(10.0), N(500.0)]);
        for k in 0..K {
            let ms = 20_000.0 + k as f64 * 100.0;
            for ty in [131, 135, 149] {
                log.rec(
                    ty,
                    &[N(ms), N(0.0), N(0.0), N(0.0), N(0.0), N(0.0), N(-9.8)],
                );
            }
            log.rec(1, &[N(ms), N(0.0), N(0.0), N(10.0)]);
            log.rec(136, &[N(ms), N(1.0), N(95_000.0), N(20.0)]);
            if k % 2 == 0 {
                let gps = [
                    N(3.0),
                    N(379_325_800.0),
                    N(1813.0),
                    N(9.0),
                    N(1.5),
                    N(42.85),
                    N(-2.68),
                    N(0.0),
                    N(514.24),
                    N(0.13),
                    N(12.5),
                    N(-0.2),
                    N(ms + 2.0),
                ];
                log.rec(130, &gps);
            }
            if k == 20 {
                log.rec(3, &[N(11.0), N(500.0)]);
                log.rec(13, &[N(10.0)]);
            }
        }
        let r = read(&log.bytes).unwrap();
        let c = &r.counts;
        assert_eq!(c.records["imu"], 3 * K as u64);
        assert_eq!(
            c.instances["imu"],
            BTreeMap::from([(0, K as u64), (1, K as u64), (2, K as u64)])
        );
        assert_eq!(
            (c.bad_records, c.rejected_values, c.skipped_bytes),
            (0, 0, 0)
        );
        assert_eq!(r.imu[0].time_us, 20_000_000);
        assert_eq!(
            r.gnss[0].time_us, 20_002_000,
            "GPS time from T, not the GPS time of week"
        );
        assert_eq!(r.gnss[0].h_acc_m, None);
        assert!((r.baro[0].pressure_hpa - 950.0).abs() < 1e-9);
        assert_eq!(
            r.firmware.as_deref(),
            Some("ArduPlane V3.1.2beta1 (834f90e8)")
        );
        // The first MODE precedes every timed record: it takes the first one's time.
        let modes: Vec<_> = r
            .modes
            .iter()
            .map(|m| (m.time_us, m.custom_mode, m.name.as_str()))
            .collect();
        assert_eq!(
            modes,
            vec![(20_000_000, 10, "AUTO"), (22_000_000, 11, "RTL")]
        );
        assert_eq!(
            r.armed,
            vec![ArmedChange {
                time_us: 22_000_000,
                armed: true
            }]
        );
        assert_eq!(r.origin, None);
    }

    #[test]
    fn synthetic_cut_at_every_offset() {
        let log = modern_log(false);
        let full = read(&log.bytes).unwrap();
        assert!(!full.counts.truncated);
        let mut prev_records = 0;
        for cut in 0..log.bytes.len() {
            let bytes = &log.bytes[..cut];
            let at_boundary = log.starts.binary_search(&cut).is_ok();
            match read(bytes) {
                Ok(r) => {
                    assert_eq!(r.counts.truncated, !at_boundary, "cut {cut}");
                    assert_eq!(r.counts.skipped_bytes, 0, "cut {cut}");
                    let n = r.counts.records["imu"];
                    assert!(n >= prev_records && n <= full.counts.records["imu"]);
                    prev_records = n;
                }
                Err(e) => assert!(
                    matches!(
                        e,
                        DataFlashError::NoImu { .. }
                            | DataFlashError::NoFmt { .. }
                            | DataFlashError::NotDataFlash { .. }
                    ),
                    "cut {cut}: {e:?}"
                ),
            }
        }
    }

    /// A tiny xorshift64 generator (deterministic, seeded).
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
            (self.next() % n.max(1) as u64) as usize
        }

        fn byte(&mut self) -> u8 {
            self.next().to_le_bytes()[0]
        }
    }

    /// Every vocabulary value is finite and every channel is in time order.
    fn assert_sane(r: &ImportedLog) {
        assert!(
            r.imu
                .iter()
                .all(|s| s.specific_force_frd_m_s2.iter().all(|v| v.is_finite()))
        );
        assert!(r.imu.windows(2).all(|w| w[0].time_us <= w[1].time_us));
        assert!(
            r.gnss
                .iter()
                .all(|g| g.lat_deg.is_finite() && g.lon_deg.is_finite() && g.alt_msl_m.is_finite())
        );
        assert!(r.gnss.windows(2).all(|w| w[0].time_us <= w[1].time_us));
        assert!(
            r.attitude
                .iter()
                .all(|a| a.yaw_rad > -std::f64::consts::PI - 1e-12
                    && a.yaw_rad <= std::f64::consts::PI + 1e-12)
        );
        assert!(r.attitude.windows(2).all(|w| w[0].time_us <= w[1].time_us));
        assert!(
            r.baro
                .iter()
                .all(|b| b.pressure_hpa.is_finite() && b.pressure_hpa > 0.0)
        );
        assert!(r.modes.windows(2).all(|w| w[0].time_us <= w[1].time_us));
        let all_times = r
            .imu
            .iter()
            .map(|s| s.time_us)
            .chain(r.gnss.iter().map(|g| g.time_us));
        assert!(all_times.into_iter().all(|t| t > 0), "never a zero time");
    }

    #[test]
    fn synthetic_mutations_never_panic() {
        let base = modern_log(true).bytes;
        let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
        for _ in 0..1500 {
            let mut b = base.clone();
            match rng.below(4) {
                0 => {
                    for _ in 0..1 + rng.below(8) {
                        let i = rng.below(b.len());
                        b[i] ^= rng.byte() | 1;
                    }
                }
                1 => {
                    let at = rng.below(b.len());
                    let junk: Vec<u8> = (0..1 + rng.below(200)).map(|_| rng.byte()).collect();
                    b.splice(at..at, junk);
                }
                2 => {
                    let at = rng.below(b.len());
                    let end = (at + 1 + rng.below(300)).min(b.len());
                    b.drain(at..end);
                }
                _ => {
                    // headers of random types sprinkled in
                    for _ in 0..1 + rng.below(5) {
                        let at = rng.below(b.len());
                        let t = rng.byte();
                        b.splice(at..at, [HEAD1, HEAD2, t]);
                    }
                }
            }
            if let Ok(r) = read(&b) {
                assert_sane(&r);
            }
        }
    }

    #[test]
    fn not_dataflash_inputs_say_what_they_are() {
        let seen = |bytes: &[u8]| match read(bytes) {
            Err(DataFlashError::NotDataFlash { seen, head }) => (seen, head),
            other => panic!("{other:?}"),
        };
        assert_eq!(seen(&[]), (Seen::Empty, "none".to_owned()));
        let mut ulog = b"ULog\x01\x12\x35\x01".to_vec();
        ulog.extend([0u8; 200]);
        assert_eq!(
            seen(&ulog),
            (Seen::ULog, "55 4c 6f 67 01 12 35 01".to_owned())
        );
        assert_eq!(seen(b"timestamp,lat,lon\n1,2,3\n").0, Seen::Text);
        let mut rng = XorShift(12345);
        let random: Vec<u8> = (0..65_536).map(|_| rng.byte()).collect();
        assert_eq!(seen(&random).0, Seen::Binary);
        for bytes in [&[][..], &ulog, &random] {
            assert!(!looks_like(bytes));
        }
        let e = read(&[HEAD1, HEAD2, 7, 1, 2, 3]).unwrap_err();
        assert_eq!(e, DataFlashError::NoFmt { len: 6 });
    }

    #[test]
    fn a_log_without_imu_is_refused() {
        let mut log = Log::new();
        log.fmt(ATT, "ATT", "QccC", "TimeUS,Roll,Pitch,Yaw");
        log.rec(ATT, &[N(1e6), N(0.0), N(0.0), N(0.0)]);
        assert_eq!(
            read(&log.bytes).unwrap_err(),
            DataFlashError::NoImu { records: 3 }
        );
    }

    #[test]
    fn formats_that_cannot_be_decoded_are_counted() {
        let mut log = Log::new();
        // An unknown format character: framed by its declared length, counted, dropped.
        log.fmt_raw(IMU, 3 + 8 + 4, "IMU", "QX", "TimeUS,AccX");
        log.bytes.extend([HEAD1, HEAD2, IMU]);
        log.bytes.extend([0u8; 12]);
        // A declared length longer than the fields (ArduPilot 3.4's BAR3): decoded.
        log.fmt_raw(BARO, 3 + 8 + 4 + 4, "BARO", "Qf", "TimeUS,Press");
        log.bytes.extend([HEAD1, HEAD2, BARO]);
        log.bytes.extend(5_000_000u64.to_le_bytes());
        log.bytes.extend(90_000f32.to_le_bytes());
        log.bytes.extend([0u8; 4]);
        let r = read(&log.bytes).unwrap();
        assert_eq!(r.counts.records["imu"], 1);
        assert_eq!(r.counts.bad_records, 1);
        assert_eq!(r.baro.len(), 1);
        assert!((r.baro[0].pressure_hpa - 900.0).abs() < 1e-9);
        assert!(r.imu.is_empty());
    }

    #[test]
    fn field_decoding() {
        assert_eq!(f16_to_f64(0x3C00), 1.0);
        assert_eq!(f16_to_f64(0xC000), -2.0);
        assert_eq!(f16_to_f64(0x0001), 2f64.powi(-24));
        assert_eq!(f16_to_f64(0x7C00), f64::INFINITY);
        assert!(f16_to_f64(0x7E00).is_nan());
        let rec = [0xA3, 0x95, 1, 0x9C, 0xFF, 0x80, 0x96, 0x98, 0x00];
        assert_eq!(
            num(
                &rec,
                Col {
                    ty: b'c',
                    offset: 3
                }
            ),
            Some(-1.0)
        );
        assert_eq!(
            num(
                &rec,
                Col {
                    ty: b'L',
                    offset: 5
                }
            ),
            Some(1.0)
        );
        assert_eq!(
            num(
                &rec,
                Col {
                    ty: b'L',
                    offset: 6
                }
            ),
            None,
            "past the end"
        );
        assert_eq!(
            int(
                &rec,
                Col {
                    ty: b'f',
                    offset: 3
                }
            ),
            None
        );
        assert!(is_firmware("APM:Copter V3.4.4-rc1 (65ffe9d7)"));
        assert!(!is_firmware("Frame: QUAD"));
        assert_eq!(mode_name(Some("ArduPlane V3.1.2"), 12), "LOITER");
        assert_eq!(mode_name(Some("ArduCopter V3.3-dev"), 16), "POSHOLD");
        assert_eq!(mode_name(None, 3), "");
    }

    // ---- real logs (../shared/data/reallogs, read in place) ----

    fn reallogs() -> Option<Vec<PathBuf>> {
        let base = std::env::var("DRIFTGUARD_DATA")
            .map(PathBuf::from)
            .unwrap_or_else(|_| {
                PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data"))
            });
        let dir = base.join("reallogs");
        let Ok(entries) = std::fs::read_dir(&dir) else {
            eprintln!(
                "dataflash real-log tests: {} absent, skipped",
                dir.display()
            );
            return None;
        };
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("bin")))
            .collect();
        files.sort();
        Some(files)
    }

    fn name(p: &Path) -> String {
        p.file_name().unwrap().to_string_lossy().into_owned()
    }

    /// Nominal rate of a channel: 1 / median step.
    fn rate_hz(times: impl Iterator<Item = u64>) -> f64 {
        let t: Vec<u64> = times.collect();
        let mut dt: Vec<u64> = t
            .windows(2)
            .map(|w| w[1] - w[0])
            .filter(|&d| d > 0)
            .collect();
        dt.sort_unstable();
        1e6 / dt[dt.len() / 2] as f64
    }

    #[test]
    fn real_logs_read() {
        let Some(files) = reallogs() else { return };
        for path in &files {
            let bytes = std::fs::read(path).unwrap();
            assert!(looks_like(&bytes), "{}", name(path));
            let r = read(&bytes).unwrap_or_else(|e| panic!("{}: {e}", name(path)));
            let c = &r.counts;
            for key in ["imu", "gnss", "attitude"] {
                assert!(c.records[key] > 0, "{} {key}", name(path));
            }
            assert!(!r.imu.is_empty() && !r.gnss.is_empty() && !r.attitude.is_empty());
            assert!(r.firmware.is_some(), "{}", name(path));
            assert_eq!(c.skipped_bytes, 0, "{}", name(path));
            assert_sane(&r);
            let mut z: Vec<f64> = r.imu.iter().map(|s| s.specific_force_frd_m_s2[2]).collect();
            z.sort_by(f64::total_cmp);
            let median_z = z[z.len() / 2];
            // ≈ −g; the vibrating 8-10-2014_11 flight has a median of −7.7 m/s²
            // (pymavlink reads the same).
            assert!(
                (-12.0..-7.0).contains(&median_z),
                "{}: median AccZ {median_z}",
                name(path)
            );
            let fix = r.gnss.iter().find(|g| g.fix_type.is_3d()).unwrap();
            assert!(
                fix.lat_deg.abs() > 1.0 && fix.lat_deg.abs() < 60.0,
                "{}",
                name(path)
            );
        }
    }

    #[test]
    fn real_logs_known_facts() {
        let Some(files) = reallogs() else { return };
        for path in &files {
            let n = name(path);
            let expected_hz = if n.starts_with("erle_pxf_copter") {
                50.0
            } else if n.starts_with("erle_pxf_plane") {
                10.0
            } else if n.starts_with("log_0036")
                || n.starts_with("TA2024")
                || n.starts_with("DeLorean")
            {
                25.0
            } else {
                continue;
            };
            let r = read(&std::fs::read(path).unwrap()).unwrap();
            let hz = rate_hz(r.imu.iter().map(|s| s.time_us));
            assert!(
                (hz / expected_hz - 1.0).abs() < 0.1,
                "{n}: IMU {hz:.1} Hz, expected {expected_hz}"
            );
            let c = &r.counts;
            if n.starts_with("erle_pxf_plane") {
                assert!(
                    r.baro.is_empty() && c.records["baro"] == 0,
                    "{n}: the plane log has no BARO"
                );
                assert!(r.firmware.as_deref().unwrap().starts_with("ArduPlane"));
                let plane_names = [
                    "MANUAL",
                    "CIRCLE",
                    "STABILIZE",
                    "FLY_BY_WIRE_A",
                    "FLY_BY_WIRE_B",
                    "AUTO",
                    "RTL",
                    "LOITER",
                    "GUIDED",
                    "TRAINING",
                    "ACRO",
                    "CRUISE",
                ];
                assert!(
                    !r.modes.is_empty()
                        && r.modes
                            .iter()
                            .all(|m| plane_names.contains(&m.name.as_str())),
                    "{n}: {:?}",
                    r.modes
                );
            } else {
                assert!(!r.baro.is_empty(), "{n}");
            }
            if n.starts_with("log_0036") {
                let imu = &c.instances["imu"];
                assert_eq!(imu.len(), 2, "{n}: IMU and IMU2");
                assert_eq!(imu[&0], imu[&1]);
                assert_eq!(r.imu.len() as u64, imu[&0]);
            }
            if n.starts_with("DeLorean") {
                assert_eq!(
                    c.instances["imu"].keys().copied().collect::<Vec<_>>(),
                    vec![0, 1]
                );
                assert_eq!(
                    c.instances["baro"].keys().copied().collect::<Vec<_>>(),
                    vec![0, 1]
                );
                let o = r.origin.unwrap();
                assert!((o.lat_deg + 35.363).abs() < 0.01 && (o.lon_deg - 149.165).abs() < 0.01);
                assert!(r.gnss.iter().all(|g| g.h_acc_m.is_some()));
                assert!(!r.armed.is_empty());
            }
            if n.starts_with("erle") {
                assert!(r.gnss.iter().all(|g| g.h_acc_m.is_none()), "{n}: no GPA");
                assert_eq!(r.origin, None);
            }
            if n.starts_with("erle_pxf_copter_10-11-2014_104") {
                let names: Vec<&str> = r.modes.iter().map(|m| m.name.as_str()).collect();
                assert!(
                    names.contains(&"ALT_HOLD")
                        && names.contains(&"LOITER")
                        && names.contains(&"RTL"),
                    "{names:?}"
                );
            }
        }
    }

    #[test]
    fn real_logs_global_position() {
        let Some(files) = reallogs() else { return };
        for path in &files {
            let n = name(path);
            let r = read(&std::fs::read(path).unwrap()).unwrap();
            if n.starts_with("erle") {
                // ArduPilot 3.2 (2014): no POS record.
                assert!(
                    r.global.is_empty() && r.counts.records["global"] == 0,
                    "{n}"
                );
                continue;
            }
            let (moving, headed) = crate::logs::assert_global_near_first_fix(&r, 1_000.0, &n);
            assert_eq!(r.counts.records["global"], r.global.len() as u64, "{n}");
            assert!(moving > 0 && headed == r.global.len(), "{n}");
        }
    }

    /// The smallest few real logs (test time).
    fn small_logs(files: &[PathBuf], n: usize) -> Vec<PathBuf> {
        let mut by_size: Vec<(u64, PathBuf)> = files
            .iter()
            .map(|p| (std::fs::metadata(p).unwrap().len(), p.clone()))
            .collect();
        by_size.sort();
        by_size.into_iter().take(n).map(|(_, p)| p).collect()
    }

    #[test]
    fn real_logs_cut_mid_record() {
        let Some(files) = reallogs() else { return };
        for path in small_logs(&files, 3) {
            let bytes = std::fs::read(&path).unwrap();
            let full = read(&bytes).unwrap();
            for frac in [0.3, 0.6, 0.9] {
                let from = (bytes.len() as f64 * frac) as usize;
                let h = from
                    + bytes[from..]
                        .windows(2)
                        .position(|w| w == [HEAD1, HEAD2])
                        .unwrap();
                for extra in [1, 2, 3, 7] {
                    let r = read(&bytes[..h + extra]).unwrap();
                    assert!(r.counts.truncated, "{} cut at {}", name(&path), h + extra);
                    assert!(r.counts.records["imu"] < full.counts.records["imu"]);
                    assert!(r.imu.len() < full.imu.len());
                    assert_sane(&r);
                }
            }
        }
    }

    #[test]
    fn real_logs_corrupted() {
        let Some(files) = reallogs() else { return };
        for (k, path) in small_logs(&files, 2).into_iter().enumerate() {
            let bytes = std::fs::read(&path).unwrap();
            let full = read(&bytes).unwrap();
            for seed in [1u64, 2, 3] {
                let mut rng = XorShift(0xD1B5_4A32_D192_ED03 ^ (seed << 8) ^ k as u64);
                let mut b = bytes.clone();
                for _ in 0..300 {
                    let i = rng.below(b.len());
                    b[i] ^= rng.byte() | 1;
                }
                let at = rng.below(b.len());
                let junk: Vec<u8> = (0..500).map(|_| rng.byte()).collect();
                b.splice(at..at, junk);
                match read(&b) {
                    Ok(r) => {
                        assert!(r.counts.skipped_bytes > 0, "{} seed {seed}", name(&path));
                        assert!(r.imu.len() as f64 > 0.8 * full.imu.len() as f64);
                        assert_sane(&r);
                    }
                    Err(e) => assert!(matches!(
                        e,
                        DataFlashError::NoImu { .. } | DataFlashError::NoFmt { .. }
                    )),
                }
            }
        }
    }
}
