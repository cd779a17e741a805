//! The record framing of a DataFlash log and its FMT records: the parser's state and
//! types, the scan over `0xA3 0x95 <type>` headers with its resync, the FMT parsing into
//! column layouts, and the parser's finish into the [`ImportedLog`].

use super::*;

/// The sensor channels counted in [`ImportCounts`], by their count keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Channel {
    Imu,
    Gnss,
    Attitude,
    Baro,
}

impl Channel {
    const ALL: [Self; 4] = [Self::Imu, Self::Gnss, Self::Attitude, Self::Baro];

    pub(super) fn key(self) -> &'static str {
        match self {
            Self::Imu => "imu",
            Self::Gnss => "gnss",
            Self::Attitude => "attitude",
            Self::Baro => "baro",
        }
    }

    pub(super) fn index(self) -> usize {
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
pub(super) struct Col {
    pub(super) ty: u8,
    pub(super) offset: usize,
}

/// Where a record's boot time is.
#[derive(Debug, Clone, Copy)]
pub(super) enum Clock {
    /// µs.
    Us(Col),
    /// ms.
    Ms(Col),
}

/// The EKF records velocity is read from, in the order preferred on a tie.
pub(super) const VELOCITY_SOURCES: [&str; 3] = ["XKF1", "NKF1", "EKF1"];

/// A `POS` record, read: time (µs), lat, lon (deg), alt MSL and above home (m).
pub(super) type PosRaw = (u64, f64, f64, f64, Option<f64>);
/// An EKF velocity sample: time (µs), NED velocity (m/s).
pub(super) type VelRaw = (u64, [f64; 3]);

/// Which instance a record is.
#[derive(Debug, Clone, Copy)]
pub(super) enum Instance {
    /// Named by the message (`IMU2` is 1).
    Fixed(u8),
    /// The `I` column.
    Column(Col),
}

/// The columns of a GPS record that the reader uses.
#[derive(Debug, Clone, Copy)]
pub(super) struct GpsCols {
    pub(super) instance: Instance,
    /// `None`: no boot-time column (the log clock is used).
    pub(super) time: Option<Clock>,
    pub(super) status: Col,
    pub(super) lat: Col,
    pub(super) lng: Col,
    pub(super) alt: Col,
    pub(super) spd: Option<Col>,
    pub(super) gcrs: Option<Col>,
    pub(super) nsats: Option<Col>,
    pub(super) hdop: Option<Col>,
}

/// What the reader does with a record type, with the columns it needs.
#[derive(Debug, Clone, Copy)]
pub(super) enum Role {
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
pub(super) struct Format {
    pub(super) length: usize,
    pub(super) role: Role,
}

/// A column as an FMT record declares it.
pub(super) struct Column<'a> {
    pub(super) name: &'a str,
    pub(super) col: Col,
}

/// An FMT record, parsed.
pub(super) struct FmtRecord<'a> {
    pub(super) ty: u8,
    pub(super) length: usize,
    pub(super) name: &'a str,
    /// `None`: the format cannot be decoded (unknown character, columns and format
    /// of different lengths, or fields longer than the record).
    pub(super) columns: Option<Vec<Column<'a>>>,
}

/// Why a record is dropped: which counter it goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Drop {
    /// A field that cannot be read (bad time, instance, status): `bad_records`.
    Bad,
    /// A sensor value not finite or out of range: `rejected_values`.
    Value,
}

/// Where an arming change comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum ArmSource {
    Arm,
    Event,
}

/// A sparse record: its time may come from the log clock.
#[derive(Debug, Clone, Copy)]
pub(super) enum EventKind {
    Mode(u32),
    Armed(bool, ArmSource),
    Origin { kind: i64, origin: LogOrigin },
}

/// A sparse record and its time (`None` until the log clock has a time).
#[derive(Debug, Clone, Copy)]
pub(super) struct Event {
    pub(super) time_us: Option<u64>,
    pub(super) kind: EventKind,
}

/// A GPA record of the primary receiver: time and (h, v, speed) accuracies.
pub(super) type Accuracy = (u64, [Option<f64>; 3]);

/// The reader's state over one pass through the bytes.
pub(super) struct Parser {
    pub(super) formats: Vec<Option<Format>>,
    pub(super) fmt_records: u64,
    pub(super) total_records: u64,
    pub(super) channel_records: [u64; 4],
    pub(super) channel_instances: [BTreeMap<u8, u64>; 4],
    pub(super) mode_records: u64,
    pub(super) armed_records: u64,
    pub(super) origin_records: u64,
    pub(super) accuracy_records: u64,
    pub(super) pos_records: u64,
    pub(super) counts: ImportCounts,
    /// The latest primary IMU / attitude / barometer time, µs.
    pub(super) clock_us: Option<u64>,
    pub(super) imu: Vec<ImuRecord>,
    pub(super) gnss: Vec<GpsRaw>,
    pub(super) accuracy: Vec<Accuracy>,
    pub(super) pos: Vec<PosRaw>,
    /// Core 0's velocity samples per [`VELOCITY_SOURCES`] entry.
    pub(super) velocity: [Vec<VelRaw>; 3],
    pub(super) attitude: Vec<AttitudeRecord>,
    pub(super) baro: Vec<BaroRecord>,
    pub(super) events: Vec<Event>,
    pub(super) firmware: Option<String>,
    pub(super) version_firmware: Option<String>,
}

impl Parser {
    pub(super) fn new() -> Self {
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
    pub(super) fn record_len(&self, msg_type: u8) -> Option<usize> {
        if msg_type == FMT_TYPE {
            return Some(FMT_LEN);
        }
        self.formats
            .get(usize::from(msg_type))
            .and_then(|f| f.as_ref())
            .map(|f| f.length)
    }

    /// Frame every record (module doc, "Damage") and hand it to [`Self::on_record`].
    pub(super) fn scan(&mut self, bytes: &[u8]) {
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

    pub(super) fn skip(&mut self, n: usize) {
        self.counts.skipped_bytes += n as u64;
    }

    pub(super) fn on_record(&mut self, msg_type: u8, rec: &[u8]) {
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
    pub(super) fn on_sensor(&mut self, role: Role, rec: &[u8]) {
        match role {
            Role::Imu {
                instance,
                time,
                acc,
            } => {
                if self.count(Channel::Imu, Some(instance), rec) == Some(0)
                    && let Some(r) = self.keep(decode_imu(rec, time, acc))
                {
                    self.set_clock(r.time_us.as_us());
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
                    self.set_clock(r.time_us.as_us());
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
                    self.set_clock(r.time_us.as_us());
                    self.baro.push(r);
                }
            }
            _ => {}
        }
    }

    /// A mode, arming or origin record.
    pub(super) fn on_sparse(&mut self, role: Role, rec: &[u8]) {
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
    pub(super) fn count(
        &mut self,
        channel: Channel,
        instance: Option<Instance>,
        rec: &[u8],
    ) -> Option<u8> {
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
    pub(super) fn keep<T>(&mut self, r: Result<T, Drop>) -> Option<T> {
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
    pub(super) fn set_clock(&mut self, t_us: u64) {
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

    pub(super) fn push_event(
        &mut self,
        rec: &[u8],
        time: Option<Clock>,
        kind: Result<EventKind, Drop>,
    ) {
        let time_us = match time {
            Some(c) => read_time(rec, c).map(Some),
            None => Ok(self.clock_us),
        };
        if let Some((time_us, kind)) = self.keep(time_us.and_then(|t| kind.map(|k| (t, k)))) {
            self.events.push(Event { time_us, kind });
        }
    }

    pub(super) fn on_fmt(&mut self, rec: &[u8]) {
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

    pub(super) fn finish(self, bytes: &[u8]) -> Result<ImportedLog, DataFlashError> {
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
        let imu = in_time_order(self.imu, |r| r.time_us.as_us(), true, bad);
        let gnss = in_time_order(
            with_accuracy(self.gnss, self.accuracy),
            |r| r.time_us.as_us(),
            true,
            bad,
        );
        let attitude = in_time_order(self.attitude, |r| r.time_us.as_us(), true, bad);
        let baro = in_time_order(self.baro, |r| r.time_us.as_us(), true, bad);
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
pub(super) fn header_at(bytes: &[u8], pos: usize) -> Option<u8> {
    match bytes.get(pos..pos.checked_add(HEADER_LEN)?)? {
        [HEAD1, HEAD2, t] => Some(*t),
        _ => None,
    }
}

/// The error for data with no readable FMT record.
pub(super) fn no_fmt(bytes: &[u8]) -> DataFlashError {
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
pub(super) fn field_size(c: u8) -> Option<usize> {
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
pub(super) fn c_str(bytes: &[u8]) -> Option<&str> {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    let s = std::str::from_utf8(bytes.get(..end)?).ok()?;
    s.is_ascii().then_some(s)
}

/// Parse an FMT record (`struct log_Format`); `None` when it cannot describe a
/// record type (bad name or a length shorter than the header).
pub(super) fn parse_fmt(rec: &[u8]) -> Option<FmtRecord<'_>> {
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
pub(super) fn layout<'a>(format: &str, labels: &'a str, length: usize) -> Option<Vec<Column<'a>>> {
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
