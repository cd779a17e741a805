//! Field decoding: the role of each record type from its name and columns, the column
//! lookups (clock, GPS columns), the typed little-endian reads of a column (integers,
//! floats, half floats, text) with range checks, and the per-record decoders (IMU,
//! GPS, accuracy, attitude, baro, origin, POS, EKF velocity).

use super::*;
use crate::time::VehicleUs;

/// The role of a record type from its name and columns.
pub(super) fn role_of(name: &str, columns: Option<&[Column<'_>]>) -> Role {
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
pub(super) fn clock_of(find: &impl Fn(&str) -> Option<Col>) -> Option<Clock> {
    find("TimeUS")
        .map(Clock::Us)
        .or_else(|| find("TimeMS").map(Clock::Ms))
}

/// The columns of a GPS record. ArduPilot ≤ 3.3 logs the GPS time of week in
/// `TimeMS` (beside `Week`) and the boot time in `T` (ms).
pub(super) fn gps_cols(find: &impl Fn(&str) -> Option<Col>, instance: Instance) -> Option<GpsCols> {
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

pub(super) fn is_integer(ty: u8) -> bool {
    matches!(
        ty,
        b'b' | b'B' | b'M' | b'h' | b'H' | b'i' | b'I' | b'q' | b'Q'
    )
}

/// `N` bytes at `offset`.
pub(super) fn le<const N: usize>(rec: &[u8], offset: usize) -> Option<[u8; N]> {
    rec.get(offset..offset.checked_add(N)?)?.try_into().ok()
}

/// An integer field, unscaled; `None` for other types.
pub(super) fn int(rec: &[u8], col: Col) -> Option<i64> {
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
pub(super) fn num(rec: &[u8], col: Col) -> Option<f64> {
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
pub(super) fn text(rec: &[u8], col: Col) -> Option<String> {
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
pub(super) fn f16_to_f64(bits: u16) -> f64 {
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

pub(super) fn instance_of(rec: &[u8], instance: Instance) -> Option<u8> {
    match instance {
        Instance::Fixed(i) => Some(i),
        Instance::Column(c) => int(rec, c).and_then(|v| u8::try_from(v).ok()),
    }
}

/// A record's boot time, µs.
pub(super) fn read_time(rec: &[u8], clock: Clock) -> Result<u64, Drop> {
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
pub(super) fn value(rec: &[u8], col: Col, lo: f64, hi: f64) -> Result<f64, Drop> {
    let v = num(rec, col).ok_or(Drop::Bad)?;
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(Drop::Value)
    }
}

/// An optional numeric field: absent column → `None`, present → checked as [`value`].
pub(super) fn opt_value(
    rec: &[u8],
    col: Option<Col>,
    lo: f64,
    hi: f64,
) -> Result<Option<f64>, Drop> {
    col.map(|c| value(rec, c, lo, hi)).transpose()
}

pub(super) fn decode_imu(rec: &[u8], time: Clock, acc: [Col; 3]) -> Result<ImuRecord, Drop> {
    let time_us = read_time(rec, time)?;
    let [x, y, z] = acc.map(|c| value(rec, c, -MAX_ACCEL_M_S2, MAX_ACCEL_M_S2));
    Ok(ImuRecord {
        source: ImuSource::FlightLog,
        time_us: VehicleUs::from_us(time_us),
        specific_force_frd_m_s2: [x?, y?, z?],
    })
}

/// AP_GPS `GPS_Status` → [`FixType`].
pub(super) fn fix_type(status: i64) -> Option<FixType> {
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

pub(super) fn decode_gps(rec: &[u8], g: &GpsCols, clock_us: Option<u64>) -> Result<GpsRaw, Drop> {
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
    let mut fix_raw = GpsRaw::position(VehicleUs::from_us(time_us), lat, lon, alt, fix, sats);
    fix_raw.hdop = hdop;
    fix_raw.ground_speed_m_s = speed;
    fix_raw.course_deg = course;
    Ok(fix_raw)
}

/// A GPA record: accuracies (m, m, m/s); AP_GPS logs 0 for "not reported".
pub(super) fn decode_accuracy(
    rec: &[u8],
    time: Clock,
    acc: [Option<Col>; 3],
) -> Result<Accuracy, Drop> {
    let time_us = read_time(rec, time)?;
    let [h, v, s] = acc.map(|c| opt_value(rec, c, 0.0, f64::MAX));
    let nonzero = |a: Option<f64>| a.filter(|&a| a > 0.0);
    Ok((time_us, [nonzero(h?), nonzero(v?), nonzero(s?)]))
}

pub(super) fn decode_attitude(
    rec: &[u8],
    time: Clock,
    rpy: [Col; 3],
) -> Result<AttitudeRecord, Drop> {
    let time_us = read_time(rec, time)?;
    let [roll, pitch, yaw] = rpy;
    let roll = value(rec, roll, -180.0, 180.0)?;
    let pitch = value(rec, pitch, -90.0, 90.0)?;
    let yaw = value(rec, yaw, -360.0, 360.0)?;
    let yaw = yaw.rem_euclid(360.0);
    let yaw = if yaw > 180.0 { yaw - 360.0 } else { yaw };
    Ok(AttitudeRecord {
        time_us: VehicleUs::from_us(time_us),
        roll_rad: roll.to_radians(),
        pitch_rad: pitch.to_radians(),
        yaw_rad: yaw.to_radians(),
    })
}

pub(super) fn decode_baro(rec: &[u8], time: Clock, press: Col) -> Result<BaroRecord, Drop> {
    let time_us = read_time(rec, time)?;
    let (lo, hi) = PRESSURE_RANGE_PA;
    let pa = value(rec, press, lo, hi)?;
    Ok(BaroRecord {
        time_us: VehicleUs::from_us(time_us),
        pressure_hpa: pa / 100.0,
    })
}

/// An ORGN record (its time is filled in by the caller).
pub(super) fn decode_origin(
    rec: &[u8],
    kind: Option<Col>,
    lla: [Col; 3],
) -> Result<EventKind, Drop> {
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
pub(super) fn decode_pos(
    rec: &[u8],
    time: Clock,
    lla: [Col; 3],
    rel: Option<Col>,
) -> Result<PosRaw, Drop> {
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
pub(super) fn decode_velocity(rec: &[u8], time: Clock, vel: [Col; 3]) -> Result<VelRaw, Drop> {
    let time_us = read_time(rec, time)?;
    let [n, e, d] = vel.map(|c| value(rec, c, -MAX_SPEED_M_S, MAX_SPEED_M_S));
    Ok((time_us, [n?, e?, d?]))
}
