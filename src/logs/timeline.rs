//! A flight log as the autopilot would have streamed it: one time-ordered sequence of
//! vocabulary records ([`TimedTelemetry`]) for the core's one door
//! ([`crate::daemon::Core::on_telemetry`]), and for the tlog export.
//!
//! What an autopilot streams and a log does not hold is made from what the log does
//! hold, and nothing else:
//!
//! - **HEARTBEAT** at 1 Hz from system 1, component 1 (the autopilot), with the mode
//!   and armed state the log recorded last (`base_mode` = custom mode enabled, plus
//!   armed), MAV_TYPE from the firmware (ArduPlane: fixed wing; otherwise quadrotor)
//!   and MAV_AUTOPILOT from the format (ArduPilot or PX4). Heartbeats are made only
//!   while the log has records: a logging gap of more than the monitor's heartbeat
//!   timeout reads as a link outage (the detectors pause), since nothing is known of
//!   the vehicle in it.
//! - **HOME_POSITION** once: the log's EKF origin when it has one, else its first 3-D
//!   fix, at that time (local position 0: home is the local origin).
//!
//! - **GLOBAL_POSITION_INT** for each record of the autopilot's fused estimate
//!   ([`ImportedLog::global`]), at its time.
//!
//! Every value is quantised to the resolution its MAVLink message carries (degE7, mm,
//! cm/s, cdeg, float32, ms stamps of ATTITUDE, SCALED_PRESSURE and
//! GLOBAL_POSITION_INT): the timeline is
//! exactly what the autopilot's stream of the same flight decodes to, so importing a
//! log and replaying its exported tlog give the same decision log byte for byte (the
//! one difference, the IMU's [`ImuSource`], is never written to it).
//!
//! A log stamped beyond what `time_boot_ms` carries (≈ 49.7 days: some PX4 SITL logs
//! stamp on the UNIX clock) is moved back to start one second after a whole second
//! before its first record; a log stamped from boot keeps its times. A
//! GLOBAL_POSITION_INT's `time_boot_ms` is made from its record's time after that
//! move (the reader's saturates on such a log).
//!
//! Ties in time go: heartbeat, home, IMU, attitude, barometer, global position, then
//! the fix, so that a fix's tick sees the samples stamped with it.

use super::{Autopilot, ImportedLog, boot_ms};
use crate::link::vocab::{
    AttitudeRecord, BaroRecord, FixType, GlobalPosition, GpsRaw, Heartbeat, HomePosition,
    ImuRecord, ImuSource, SystemStatus, Telemetry, TimedTelemetry,
};
use crate::time::VehicleUs;

/// The autopilot's system id in a timeline.
pub const LOG_SYSTEM_ID: u8 = 1;
/// The heartbeat period, µs.
const HEARTBEAT_PERIOD_US: u64 = 1_000_000;
/// A record-free span longer than this has no heartbeats (µs).
const SILENCE_US: u64 = 1_000_000;
/// MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.
const CUSTOM_MODE_ENABLED: u8 = 1;
/// MAV_MODE_FLAG_SAFETY_ARMED.
const SAFETY_ARMED: u8 = 128;
/// MAV_TYPE_FIXED_WING, MAV_TYPE_QUADROTOR.
const MAV_TYPE_FIXED_WING: u8 = 1;
const MAV_TYPE_QUADROTOR: u8 = 2;
/// MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4.
const MAV_AUTOPILOT_ARDUPILOTMEGA: u8 = 3;
const MAV_AUTOPILOT_PX4: u8 = 12;

/// Tie order of the kinds at one time.
fn rank(t: &Telemetry) -> u8 {
    match t {
        Telemetry::Heartbeat(_) => 0,
        Telemetry::HomePosition(_) => 1,
        Telemetry::Imu(_) => 2,
        Telemetry::Attitude(_) => 3,
        Telemetry::Baro(_) => 4,
        Telemetry::GlobalPosition(_) => 5,
        _ => 6,
    }
}

fn e7(deg: f64) -> f64 {
    f64::from((deg * 1e7).round() as i32) * 1e-7
}
fn mm(m: f64) -> f64 {
    f64::from((m * 1e3).round() as i32) * 1e-3
}
fn f32q(x: f64) -> f64 {
    f64::from(x as f32)
}
/// A u16 field in hundredths (cm/s, cdeg, DOP × 100), `None` kept.
fn centi(v: Option<f64>) -> Option<f64> {
    v.map(|v| f64::from((v * 1e2).round().clamp(0.0, f64::from(u16::MAX - 1)) as u16) * 1e-2)
}
/// A u32 accuracy in mm (1e-5 deg for the heading), 0 = not sent.
fn acc(v: Option<f64>, scale: f64) -> Option<f64> {
    v.and_then(|v| {
        let n = (v / scale).round().clamp(0.0, f64::from(u32::MAX - 1)) as u32;
        (n != 0).then(|| f64::from(n) * scale)
    })
}
fn ms_us(t: VehicleUs) -> VehicleUs {
    VehicleUs::from_ms(t.as_us() / 1_000)
}

/// A fix as GPS_RAW_INT carries it.
#[must_use]
pub fn wire_fix(f: &GpsRaw) -> GpsRaw {
    GpsRaw {
        time_us: f.time_us,
        lat_deg: e7(f.lat_deg),
        lon_deg: e7(f.lon_deg),
        alt_msl_m: mm(f.alt_msl_m),
        alt_ellipsoid_m: f.alt_ellipsoid_m.map(mm).filter(|&a| a != 0.0),
        hdop: centi(f.hdop),
        vdop: centi(f.vdop),
        ground_speed_m_s: centi(f.ground_speed_m_s),
        course_deg: centi(f.course_deg.map(|c| c.rem_euclid(360.0))).map(|c| c.min(359.99)),
        fix_type: f.fix_type,
        satellites_visible: f.satellites_visible.filter(|&n| n != u8::MAX),
        h_acc_m: acc(f.h_acc_m, 1e-3),
        v_acc_m: acc(f.v_acc_m, 1e-3),
        vel_acc_m_s: acc(f.vel_acc_m_s, 1e-3),
        hdg_acc_deg: acc(f.hdg_acc_deg, 1e-5),
    }
}

/// An IMU sample as HIGHRES_IMU carries it (float32 m/s², µs stamp).
#[must_use]
pub fn wire_imu(r: &ImuRecord) -> ImuRecord {
    let f = r.specific_force_frd_m_s2;
    ImuRecord {
        source: r.source,
        time_us: r.time_us,
        specific_force_frd_m_s2: [f32q(f[0]), f32q(f[1]), f32q(f[2])],
    }
}

/// An attitude as ATTITUDE carries it (float32 rad, ms stamp).
#[must_use]
pub fn wire_attitude(a: &AttitudeRecord) -> AttitudeRecord {
    AttitudeRecord {
        time_us: ms_us(a.time_us),
        roll_rad: f32q(a.roll_rad),
        pitch_rad: f32q(a.pitch_rad),
        yaw_rad: f32q(a.yaw_rad),
    }
}

/// A pressure as SCALED_PRESSURE carries it (float32 hPa, ms stamp).
#[must_use]
pub fn wire_baro(b: &BaroRecord) -> BaroRecord {
    BaroRecord {
        time_us: ms_us(b.time_us),
        pressure_hpa: f32q(b.pressure_hpa),
    }
}

/// An i16 field in hundredths (cm/s), saturated.
fn centi_i16(v: f64) -> f64 {
    f64::from(
        (v * 1e2)
            .round()
            .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16,
    ) * 1e-2
}

/// A fused estimate as GLOBAL_POSITION_INT carries it (degE7, mm, cm/s on i16, cdeg
/// on u16 with `u16::MAX` unknown; `time_boot_ms` as is).
#[must_use]
pub fn wire_global(g: &GlobalPosition) -> GlobalPosition {
    GlobalPosition {
        time_boot_ms: g.time_boot_ms,
        lat_deg: e7(g.lat_deg),
        lon_deg: e7(g.lon_deg),
        alt_msl_m: mm(g.alt_msl_m),
        relative_alt_m: mm(g.relative_alt_m),
        vn_m_s: centi_i16(g.vn_m_s),
        ve_m_s: centi_i16(g.ve_m_s),
        vd_m_s: centi_i16(g.vd_m_s),
        heading_deg: centi(g.heading_deg.map(|h| h.rem_euclid(360.0))).map(|h| h.min(359.99)),
    }
}

/// The largest time (µs) ATTITUDE's and SCALED_PRESSURE's `time_boot_ms` can carry.
const BOOT_MS_MAX_US: u64 = u32::MAX as u64 * 1_000;

/// What to subtract from every time of a log whose stamps do not fit MAVLink's
/// `time_boot_ms` (some PX4 SITL logs stamp on the UNIX clock): the first record's
/// time, rounded down to a whole second, less one second. 0 for logs stamped from
/// boot, which keep their own times.
fn epoch_offset_us(sorted: &[TimedTelemetry]) -> u64 {
    match (sorted.first(), sorted.last()) {
        (Some(first), Some(last)) if last.time_us > BOOT_MS_MAX_US => {
            (first.time_us / 1_000_000).saturating_sub(1) * 1_000_000
        }
        _ => 0,
    }
}

/// `r` and its stamp moved back by `offset_us`.
fn shift(r: &mut TimedTelemetry, offset_us: u64) {
    r.time_us = r.time_us.saturating_sub(offset_us);
    match &mut r.telemetry {
        Telemetry::Imu(i) => i.time_us = i.time_us.saturating_sub_us(offset_us),
        Telemetry::Attitude(a) => a.time_us = a.time_us.saturating_sub_us(offset_us),
        Telemetry::Baro(b) => b.time_us = b.time_us.saturating_sub_us(offset_us),
        Telemetry::GpsRaw(f) => f.time_us = f.time_us.saturating_sub_us(offset_us),
        // Made from the record's own time (µs), which the reader's saturated
        // `time_boot_ms` may have lost (module doc).
        Telemetry::GlobalPosition(g) => g.time_boot_ms = boot_ms(r.time_us),
        _ => {}
    }
}

impl ImportedLog {
    /// MAV_TYPE of the vehicle (from the firmware string).
    #[must_use]
    pub fn mav_type(&self) -> u8 {
        match &self.firmware {
            Some(f) if f.contains("ArduPlane") => MAV_TYPE_FIXED_WING,
            _ => MAV_TYPE_QUADROTOR,
        }
    }

    /// Where home is: the EKF origin, else the first 3-D fix; with its time.
    #[must_use]
    pub fn home(&self) -> Option<(u64, HomePosition)> {
        let (time_us, lat, lon, alt) = match self.origin {
            Some(o) => (o.time_us, o.lat_deg, o.lon_deg, o.alt_msl_m),
            None => {
                let f = self.gnss.iter().find(|f| f.fix_type.is_3d())?;
                (f.time_us.as_us(), f.lat_deg, f.lon_deg, f.alt_msl_m)
            }
        };
        Some((
            time_us,
            HomePosition {
                lat_deg: e7(lat),
                lon_deg: e7(lon),
                alt_msl_m: mm(alt),
                local_ned_m: [0.0; 3],
                time_us: VehicleUs::ZERO,
            },
        ))
    }

    /// The whole flight as the autopilot would have streamed it (see the module doc).
    #[must_use]
    pub fn timeline(&self) -> Vec<TimedTelemetry> {
        let mut out: Vec<TimedTelemetry> = Vec::with_capacity(
            self.imu.len()
                + self.attitude.len()
                + self.baro.len()
                + self.gnss.len()
                + self.global.len()
                + 64,
        );
        let at = |time_us, telemetry| TimedTelemetry { time_us, telemetry };
        out.extend(self.imu.iter().map(|r| {
            let r = ImuRecord {
                source: ImuSource::FlightLog,
                ..wire_imu(r)
            };
            at(r.time_us.as_us(), Telemetry::Imu(r))
        }));
        out.extend(self.attitude.iter().map(|a| {
            let a = wire_attitude(a);
            at(a.time_us.as_us(), Telemetry::Attitude(a))
        }));
        out.extend(self.baro.iter().map(|b| {
            let b = wire_baro(b);
            at(b.time_us.as_us(), Telemetry::Baro(b))
        }));
        out.extend(
            self.gnss
                .iter()
                .map(|f| at(f.time_us.as_us(), Telemetry::GpsRaw(wire_fix(f)))),
        );
        out.extend(self.global.iter().map(|g| {
            // On the ms grid, as its stamp (the tlog's time is the record's).
            at(
                ms_us(VehicleUs::from_us(g.time_us)).as_us(),
                Telemetry::GlobalPosition(wire_global(&g.position)),
            )
        }));
        out.sort_by_key(|r| (r.time_us, rank(&r.telemetry)));
        let offset_us = epoch_offset_us(&out);
        if offset_us > 0 {
            for r in &mut out {
                shift(r, offset_us);
            }
        }
        let heartbeats = self.heartbeats(&out);
        out.extend(heartbeats);
        if let Some((t, home)) = self.home() {
            out.push(at(
                t.saturating_sub(offset_us),
                Telemetry::HomePosition(home),
            ));
        }
        out.sort_by_key(|r| (r.time_us, rank(&r.telemetry)));
        out
    }

    /// 1 Hz heartbeats over the spans where `records` (time-ordered) has records.
    fn heartbeats(&self, records: &[TimedTelemetry]) -> Vec<TimedTelemetry> {
        let mut out = Vec::new();
        let mut next_us: Option<u64> = None;
        let mut last_us: Option<u64> = None;
        for r in records {
            let t = r.time_us;
            if last_us.is_some_and(|l| t.saturating_sub(l) > SILENCE_US) {
                next_us = None;
            }
            last_us = Some(t);
            while next_us.is_none_or(|n| n <= t) {
                let beat_us = next_us.unwrap_or(t);
                out.push(TimedTelemetry {
                    time_us: beat_us,
                    telemetry: Telemetry::Heartbeat(self.heartbeat_at(beat_us)),
                });
                next_us = Some(beat_us + HEARTBEAT_PERIOD_US);
            }
        }
        out
    }

    /// The heartbeat the autopilot sends at `t_us`.
    #[must_use]
    pub fn heartbeat_at(&self, t_us: u64) -> Heartbeat {
        let custom_mode = self
            .modes
            .iter()
            .take_while(|m| m.time_us <= t_us)
            .last()
            .map_or(0, |m| m.custom_mode);
        let armed = self
            .armed
            .iter()
            .take_while(|a| a.time_us <= t_us)
            .last()
            .is_some_and(|a| a.armed);
        Heartbeat {
            system_id: LOG_SYSTEM_ID,
            component_id: 1,
            mav_type: self.mav_type(),
            autopilot: match self.autopilot {
                Autopilot::ArduPilot => MAV_AUTOPILOT_ARDUPILOTMEGA,
                Autopilot::Px4 => MAV_AUTOPILOT_PX4,
            },
            base_mode: CUSTOM_MODE_ENABLED | if armed { SAFETY_ARMED } else { 0 },
            custom_mode,
            armed,
            system_status: if armed {
                SystemStatus::Active
            } else {
                SystemStatus::Standby
            },
            mavlink_version: 3,
        }
    }

    /// Seconds of the log holding both an IMU sample and a 3-D fix (the check's
    /// possible span): from the first to the last 3-D fix.
    #[must_use]
    pub fn fix_span_s(&self) -> f64 {
        let mut fixes = self.gnss.iter().filter(|f| f.fix_type >= FixType::Fix3d);
        match (fixes.next(), fixes.next_back()) {
            (Some(a), Some(b)) => b.time_us.saturating_sub(a.time_us) as f64 * 1e-6,
            _ => 0.0,
        }
    }
}
