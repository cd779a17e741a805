//! The messages an autopilot streams, built from vocabulary records: a flight log's
//! timeline ([`crate::logs::ImportedLog::timeline`]) written as the tlog a ground
//! station would have recorded of the same flight (`driftguard replay FILE
//! --export-tlog OUT`), so the live path (decode, watchdog, stamps, brain) can be run
//! on the same data, and pymavlink reads it.
//!
//! The encoding is the decoder's ([`super::telemetry`]) inverse on the records the
//! timeline holds: HEARTBEAT, GPS_RAW_INT (with the MAVLink 2 extension fields),
//! HIGHRES_IMU (every IMU source), ATTITUDE, SCALED_PRESSURE, GLOBAL_POSITION_INT and
//! HOME_POSITION. A
//! timeline's values are already on the wire's grid (degE7, mm, cm/s, float32, ms
//! stamps), so they decode back to themselves; records of other kinds are not
//! written (counted by [`write_tlog`]'s caller). Frames are MAVLink 2 from system
//! [`crate::logs::timeline::LOG_SYSTEM_ID`]'s autopilot (component 1), sequence
//! numbers counting up; the tlog timestamp is the record's time.

use crate::time::VehicleUs;
use std::io::Write;

use num_traits::FromPrimitive as _;

use super::tlog::{TlogError, TlogWriter};
use super::vocab::{FixType, SystemStatus, Telemetry, TimedTelemetry};
use super::{MavHeader, MavMessage, MavlinkVersion, dialect};

fn fix_type(f: FixType) -> dialect::GpsFixType {
    use dialect::GpsFixType as F;
    match f {
        FixType::NoGps => F::GPS_FIX_TYPE_NO_GPS,
        FixType::NoFix => F::GPS_FIX_TYPE_NO_FIX,
        FixType::Fix2d => F::GPS_FIX_TYPE_2D_FIX,
        FixType::Fix3d => F::GPS_FIX_TYPE_3D_FIX,
        FixType::Dgps => F::GPS_FIX_TYPE_DGPS,
        FixType::RtkFloat => F::GPS_FIX_TYPE_RTK_FLOAT,
        FixType::RtkFixed => F::GPS_FIX_TYPE_RTK_FIXED,
        FixType::Static => F::GPS_FIX_TYPE_STATIC,
        FixType::Ppp => F::GPS_FIX_TYPE_PPP,
    }
}

fn system_status(s: SystemStatus) -> dialect::MavState {
    use dialect::MavState as S;
    match s {
        SystemStatus::Uninit => S::MAV_STATE_UNINIT,
        SystemStatus::Boot => S::MAV_STATE_BOOT,
        SystemStatus::Calibrating => S::MAV_STATE_CALIBRATING,
        SystemStatus::Standby => S::MAV_STATE_STANDBY,
        SystemStatus::Active => S::MAV_STATE_ACTIVE,
        SystemStatus::Critical => S::MAV_STATE_CRITICAL,
        SystemStatus::Emergency => S::MAV_STATE_EMERGENCY,
        SystemStatus::Poweroff => S::MAV_STATE_POWEROFF,
        SystemStatus::FlightTermination => S::MAV_STATE_FLIGHT_TERMINATION,
    }
}

fn e7(deg: f64) -> i32 {
    (deg * 1e7).round() as i32
}
fn mm(m: f64) -> i32 {
    (m * 1e3).round() as i32
}
/// A u16 in hundredths, `None` = UINT16_MAX (unknown).
fn centi(v: Option<f64>) -> u16 {
    v.map_or(u16::MAX, |v| (v * 1e2).round() as u16)
}
/// A u32 accuracy, `None` = 0 (not sent).
fn acc(v: Option<f64>, scale: f64) -> u32 {
    v.map_or(0, |v| (v / scale).round() as u32)
}
/// An i16 in hundredths (cm/s), saturated.
fn centi_i16(v: f64) -> i16 {
    (v * 1e2).round() as i16
}
fn ms(t: VehicleUs) -> u32 {
    t.as_boot_ms()
}

/// The MAVLink message an autopilot sends for `t`, if it is one of the kinds a
/// timeline holds.
#[must_use]
pub fn autopilot_message(t: &Telemetry) -> Option<MavMessage> {
    Some(match t {
        Telemetry::Heartbeat(hb) => MavMessage::HEARTBEAT(dialect::HEARTBEAT_DATA {
            custom_mode: hb.custom_mode,
            mavtype: dialect::MavType::from_u8(hb.mav_type).unwrap_or_default(),
            autopilot: dialect::MavAutopilot::from_u8(hb.autopilot).unwrap_or_default(),
            base_mode: dialect::MavModeFlag::from_bits_truncate(hb.base_mode),
            system_status: system_status(hb.system_status),
            mavlink_version: hb.mavlink_version,
        }),
        Telemetry::GpsRaw(f) => MavMessage::GPS_RAW_INT(dialect::GPS_RAW_INT_DATA {
            time_usec: f.time_us.as_us(),
            lat: e7(f.lat_deg),
            lon: e7(f.lon_deg),
            alt: mm(f.alt_msl_m),
            eph: centi(f.hdop),
            epv: centi(f.vdop),
            vel: centi(f.ground_speed_m_s),
            cog: centi(f.course_deg),
            fix_type: fix_type(f.fix_type),
            satellites_visible: f.satellites_visible.unwrap_or(u8::MAX),
            alt_ellipsoid: f.alt_ellipsoid_m.map_or(0, mm),
            h_acc: acc(f.h_acc_m, 1e-3),
            v_acc: acc(f.v_acc_m, 1e-3),
            vel_acc: acc(f.vel_acc_m_s, 1e-3),
            hdg_acc: acc(f.hdg_acc_deg, 1e-5),
            yaw: 0,
        }),
        Telemetry::Imu(i) => {
            let f = i.specific_force_frd_m_s2;
            MavMessage::HIGHRES_IMU(dialect::HIGHRES_IMU_DATA {
                time_usec: i.time_us.as_us(),
                xacc: f[0] as f32,
                yacc: f[1] as f32,
                zacc: f[2] as f32,
                ..Default::default()
            })
        }
        Telemetry::Attitude(a) => MavMessage::ATTITUDE(dialect::ATTITUDE_DATA {
            time_boot_ms: ms(a.time_us),
            roll: a.roll_rad as f32,
            pitch: a.pitch_rad as f32,
            yaw: a.yaw_rad as f32,
            ..Default::default()
        }),
        Telemetry::Baro(b) => MavMessage::SCALED_PRESSURE(dialect::SCALED_PRESSURE_DATA {
            time_boot_ms: ms(b.time_us),
            press_abs: b.pressure_hpa as f32,
            ..Default::default()
        }),
        Telemetry::GlobalPosition(g) => {
            MavMessage::GLOBAL_POSITION_INT(dialect::GLOBAL_POSITION_INT_DATA {
                time_boot_ms: g.time_boot_ms,
                lat: e7(g.lat_deg),
                lon: e7(g.lon_deg),
                alt: mm(g.alt_msl_m),
                relative_alt: mm(g.relative_alt_m),
                vx: centi_i16(g.vn_m_s),
                vy: centi_i16(g.ve_m_s),
                vz: centi_i16(g.vd_m_s),
                // [0, 360) as the decoder reads it (a heading that rounds to 360 is 359.99).
                hdg: g
                    .heading_deg
                    .map_or(u16::MAX, |h| centi(Some(h.rem_euclid(360.0))).min(35_999)),
            })
        }
        Telemetry::HomePosition(h) => MavMessage::HOME_POSITION(dialect::HOME_POSITION_DATA {
            latitude: e7(h.lat_deg),
            longitude: e7(h.lon_deg),
            altitude: mm(h.alt_msl_m),
            x: h.local_ned_m[0] as f32,
            y: h.local_ned_m[1] as f32,
            z: h.local_ned_m[2] as f32,
            q: [1.0, 0.0, 0.0, 0.0],
            time_usec: h.time_us.as_us(),
            ..Default::default()
        }),
        _ => return None,
    })
}

/// What [`write_tlog`] wrote.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ExportCounts {
    /// Frames written.
    pub frames: u64,
    /// Records of a kind an autopilot does not stream (not written).
    pub not_written: u64,
}

/// Write `timeline` as a tlog into `out`: one MAVLink 2 frame per record, from
/// `system_id`'s autopilot, at the record's time.
///
/// # Errors
/// [`TlogError::Io`].
pub fn write_tlog<W: Write>(
    timeline: &[TimedTelemetry],
    system_id: u8,
    out: W,
) -> Result<ExportCounts, TlogError> {
    let mut writer = TlogWriter::new(out);
    let mut counts = ExportCounts::default();
    let mut sequence: u8 = 0;
    for r in timeline {
        let Some(message) = autopilot_message(&r.telemetry) else {
            counts.not_written += 1;
            continue;
        };
        let header = MavHeader {
            system_id: u32::from(system_id),
            component_id: 1,
            sequence,
        };
        sequence = sequence.wrapping_add(1);
        writer.write_message(r.time_us, header, MavlinkVersion::V2, &message)?;
        counts.frames += 1;
    }
    writer.flush()?;
    Ok(counts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::telemetry::{Decoded, TelemetryDecoder};
    use crate::link::tlog::TlogReader;
    use crate::link::vocab::{
        AttitudeRecord, BaroRecord, GlobalPosition, GpsRaw, Heartbeat, HomePosition, ImuRecord,
        ImuSource, TargetSystem,
    };
    use crate::logs::timeline::{wire_attitude, wire_baro, wire_fix, wire_global, wire_imu};

    fn records() -> Vec<TimedTelemetry> {
        let at = |time_us, telemetry| TimedTelemetry { time_us, telemetry };
        let mut fix = GpsRaw::position(
            VehicleUs::from_us(2_000_000),
            43.123_456_7,
            -2.765_432_1,
            120.345,
            FixType::Fix3d,
            Some(7),
        );
        fix.hdop = Some(1.23);
        fix.ground_speed_m_s = Some(4.56);
        fix.course_deg = Some(271.5);
        fix.h_acc_m = Some(2.5);
        vec![
            at(
                1_000_000,
                Telemetry::Heartbeat(Heartbeat {
                    system_id: 1,
                    component_id: 1,
                    mav_type: 2,
                    autopilot: 3,
                    base_mode: 129,
                    custom_mode: 5,
                    armed: true,
                    system_status: SystemStatus::Active,
                    mavlink_version: 3,
                }),
            ),
            at(
                1_500_000,
                Telemetry::HomePosition(HomePosition {
                    lat_deg: 43.123_456_7,
                    lon_deg: -2.765_432_1,
                    alt_msl_m: 120.345,
                    local_ned_m: [0.0; 3],
                    time_us: VehicleUs::from_us(0),
                }),
            ),
            at(
                1_980_000,
                Telemetry::Imu(ImuRecord {
                    source: ImuSource::HighresImu,
                    time_us: VehicleUs::from_us(1_980_000),
                    specific_force_frd_m_s2: [0.25, -0.5, -9.75],
                }),
            ),
            at(
                1_990_000,
                Telemetry::Attitude(AttitudeRecord {
                    time_us: VehicleUs::from_us(1_990_000),
                    roll_rad: 0.125,
                    pitch_rad: -0.0625,
                    yaw_rad: 1.5,
                }),
            ),
            at(
                1_995_000,
                Telemetry::Baro(BaroRecord {
                    time_us: VehicleUs::from_us(1_995_000),
                    pressure_hpa: 1_001.25,
                }),
            ),
            at(
                1_997_000,
                Telemetry::GlobalPosition(GlobalPosition {
                    time_boot_ms: 1_997,
                    lat_deg: 43.123_456_789,
                    lon_deg: -2.765_432_123,
                    alt_msl_m: 120.345_6,
                    relative_alt_m: -3.210_4,
                    vn_m_s: 1.234_5,
                    ve_m_s: -0.555,
                    vd_m_s: 0.014,
                    heading_deg: Some(359.996),
                }),
            ),
            at(
                1_998_000,
                Telemetry::GlobalPosition(GlobalPosition {
                    time_boot_ms: 1_998,
                    lat_deg: -89.9,
                    lon_deg: 179.9,
                    alt_msl_m: -10.0,
                    relative_alt_m: 0.0,
                    vn_m_s: 400.0,
                    ve_m_s: -400.0,
                    vd_m_s: 0.0,
                    heading_deg: None,
                }),
            ),
            at(2_000_000, Telemetry::GpsRaw(fix)),
        ]
    }

    #[test]
    fn an_exported_timeline_decodes_back_to_itself() {
        let timeline = records();
        let mut bytes = Vec::new();
        let counts = write_tlog(&timeline, 1, &mut bytes).unwrap();
        assert_eq!(counts.frames, 8);
        let mut reader = TlogReader::new(&bytes[..]);
        let mut decoder = TelemetryDecoder::new(TargetSystem::Fixed(1));
        let mut back = Vec::new();
        while let Some(e) = reader.next_entry().unwrap() {
            match decoder.decode(&e.header, &e.message).unwrap() {
                Decoded::Telemetry(t) => back.push(TimedTelemetry {
                    time_us: e.time_us(),
                    telemetry: t,
                }),
                other => panic!("{other:?}"),
            }
        }
        assert_eq!(back.len(), timeline.len());
        for (a, b) in timeline.iter().zip(&back) {
            assert_eq!(a.time_us, b.time_us);
            // The wire's grid: what a timeline holds decodes back exactly.
            let expected = match &a.telemetry {
                Telemetry::GpsRaw(f) => Telemetry::GpsRaw(wire_fix(f)),
                Telemetry::Imu(i) => Telemetry::Imu(wire_imu(i)),
                Telemetry::Attitude(x) => Telemetry::Attitude(wire_attitude(x)),
                Telemetry::Baro(x) => Telemetry::Baro(wire_baro(x)),
                Telemetry::GlobalPosition(g) => Telemetry::GlobalPosition(wire_global(g)),
                other => other.clone(),
            };
            assert_eq!(b.telemetry, expected);
        }
        let Telemetry::GpsRaw(f) = &back[7].telemetry else {
            panic!("{:?}", back[7]);
        };
        let Telemetry::GlobalPosition(g) = &back[5].telemetry else {
            panic!("{:?}", back[5]);
        };
        assert_eq!(g.time_boot_ms, 1_997);
        assert_eq!(g.heading_deg, Some(359.99));
        assert!((g.vn_m_s - 1.23).abs() < 1e-9 && (g.relative_alt_m + 3.21).abs() < 1e-9);
        let Telemetry::GlobalPosition(g) = &back[6].telemetry else {
            panic!("{:?}", back[6]);
        };
        // i16 cm/s saturates; an unknown heading stays unknown.
        assert!((g.vn_m_s - 327.67).abs() < 1e-9 && (g.ve_m_s + 327.68).abs() < 1e-9);
        assert_eq!(g.heading_deg, None);
        assert_eq!(
            (f.hdop, f.v_acc_m, f.satellites_visible),
            (Some(1.23), None, Some(7))
        );
        assert!((f.ground_speed_m_s.unwrap() - 4.56).abs() < 1e-9);
        assert!((f.h_acc_m.unwrap() - 2.5).abs() < 1e-9);
    }
}
