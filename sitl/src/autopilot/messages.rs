//! MAVLink messages built from the world's [`Observation`]: the SITL
//! autopilot's telemetry, with every field set explicitly (the generated
//! `Default` of a bitflags field is its first flag, not empty).
//!
//! Conversions happen here and only here (the link boundary): local ENU metres →
//! WGS84 degE7 / mm through the scenario's [`LocalFrame`]; ENU velocities →
//! NED cm/s. Altitudes: the world has no geoid model, so "MSL" altitudes are
//! the WGS84 ellipsoidal heights (GPS_RAW_INT sends both fields equal).
//!
//! What each message carries:
//! - GPS_RAW_INT: the receiver (eq 2–7), spoofed or not (eq 13–14): position
//!   of the last solve (held with NO_FIX when this tick's solve failed),
//!   HDOP/VDOP, satellites used, h_acc = σ·HDOP, v_acc = σ·VDOP (σ the code
//!   noise). `vel`/`cog`/`vel_acc` carry the receiver's velocity solution from
//!   its range rates ("unknown" when it has none).
//! - NAMED_VALUE_FLOAT `GPS_CHI2` (χ² of the post-fit residuals, eq 7) and
//!   `GPS_NSAT` (satellites used): a documented SITL extension sent right
//!   after each GPS_RAW_INT so the conventional χ² detector runs over MAVLink.
//! - GLOBAL_POSITION_INT: the estimator (GNSS-aided or inertial).
//! - ADSB_VEHICLE: the obstacle's track (not spoofed).
//! - SIM_STATE: the ground truth (rehearsals score true deviation on it).
//! - HIGHRES_IMU, SCALED_IMU, RAW_IMU, ATTITUDE, SCALED_PRESSURE: one IMU /
//!   attitude / barometer sample ([`crate::sensors::ImuSample`]), stamped with
//!   the sample's own time. HIGHRES_IMU in SI floats (m/s² FRD specific
//!   force: level at rest z ≈ −9.81; rad/s; hPa; m; °C) with `fields_updated`
//!   naming exactly what is set (no magnetometer, no differential pressure);
//!   SCALED_IMU in mG and mrad/s, rounded to integers; RAW_IMU carries the
//!   same scaled mG values, as ArduPilot sends it (the MAVLink spec: "on
//!   ArduPilot platforms, this message is identical to SCALED_IMU"); ATTITUDE
//!   the published attitude with the gyro's body rates; SCALED_PRESSURE
//!   press_abs hPa, press_diff 0, temperature cdegC. No field is ever NaN: a
//!   non-finite value goes out as 0 (integers saturate).
//! - The ground-station messages (AUTOPILOT_VERSION, EXTENDED_SYS_STATE,
//!   BATTERY_STATUS, LOCAL_POSITION_NED, ATTITUDE_QUATERNION, VFR_HUD,
//!   MESSAGE_INTERVAL, PARAM_VALUE): see `gcs`; PX4's (ESTIMATOR_STATUS,
//!   ALTITUDE, PX4's AUTOPILOT_VERSION): see `px4`.
//! - SYS_STATUS, HOME_POSITION (home = the ENU origin), EKF_STATUS_REPORT
//!   (flags and variances of the estimator stand-in: without GNSS aiding the
//!   horizontal position is relative only, `EKF_POS_HORIZ_ABS` is cleared).

mod gcs;
mod px4;

pub use self::gcs::*;
pub use self::px4::*;

use crate::geo::LocalFrame;
use crate::sensors::{G0_M_S2, ImuSample};
use crate::world::{Aiding, Observation, Source};
use mavlink::dialects::all as dialect;
use nalgebra::Vector3;

/// The dialect's message type.
pub type MavMessage = dialect::MavMessage;

/// MAVLink message ids the autopilot can stream or send on request.
pub mod ids {
    /// HEARTBEAT.
    pub const HEARTBEAT: u32 = 0;
    /// SYS_STATUS.
    pub const SYS_STATUS: u32 = 1;
    /// GPS_RAW_INT.
    pub const GPS_RAW_INT: u32 = 24;
    /// GLOBAL_POSITION_INT.
    pub const GLOBAL_POSITION_INT: u32 = 33;
    /// SIM_STATE.
    pub const SIM_STATE: u32 = 108;
    /// EKF_STATUS_REPORT.
    pub const EKF_STATUS_REPORT: u32 = 193;
    /// HOME_POSITION.
    pub const HOME_POSITION: u32 = 242;
    /// GPS_GLOBAL_ORIGIN (on request only: the local origin, which is home).
    pub const GPS_GLOBAL_ORIGIN: u32 = 49;
    /// ADSB_VEHICLE.
    pub const ADSB_VEHICLE: u32 = 246;
    /// SCALED_IMU.
    pub const SCALED_IMU: u32 = 26;
    /// RAW_IMU.
    pub const RAW_IMU: u32 = 27;
    /// SCALED_PRESSURE.
    pub const SCALED_PRESSURE: u32 = 29;
    /// ATTITUDE.
    pub const ATTITUDE: u32 = 30;
    /// HIGHRES_IMU.
    pub const HIGHRES_IMU: u32 = 105;
    /// ATTITUDE_QUATERNION.
    pub const ATTITUDE_QUATERNION: u32 = 31;
    /// LOCAL_POSITION_NED.
    pub const LOCAL_POSITION_NED: u32 = 32;
    /// VFR_HUD.
    pub const VFR_HUD: u32 = 74;
    /// AUTOPILOT_VERSION (on request only).
    pub const AUTOPILOT_VERSION: u32 = 148;
    /// BATTERY_STATUS.
    pub const BATTERY_STATUS: u32 = 147;
    /// EXTENDED_SYS_STATE.
    pub const EXTENDED_SYS_STATE: u32 = 245;
    /// ALTITUDE (PX4 only).
    pub const ALTITUDE: u32 = 141;
    /// ESTIMATOR_STATUS (PX4 only).
    pub const ESTIMATOR_STATUS: u32 = 230;
    /// The streams only PX4 has (an ArduPilot SITL answers them as unknown).
    pub const PX4_ONLY: [u32; 2] = [ALTITUDE, ESTIMATOR_STATUS];
    /// The streams only ArduPilot has (a PX4 SITL answers them as unknown).
    pub const ARDUPILOT_ONLY: [u32; 1] = [EKF_STATUS_REPORT];
    /// The sensor streams, sent per IMU sample (up to the IMU rate, the
    /// exception to one instance per tick), in this order within a sample;
    /// all of a tick's samples go out before the [`STREAMS`] of the tick.
    pub const SENSOR_STREAMS: [u32; 6] = [
        HIGHRES_IMU,
        SCALED_IMU,
        RAW_IMU,
        ATTITUDE,
        SCALED_PRESSURE,
        ATTITUDE_QUATERNION,
    ];
    /// Every stream SET_MESSAGE_INTERVAL may start, in the order they are
    /// sent within one tick (GPS_RAW_INT last: it is the companion's tick).
    /// The ground-station streams (EXTENDED_SYS_STATE, BATTERY_STATUS, VFR_HUD,
    /// LOCAL_POSITION_NED) and PX4's (ESTIMATOR_STATUS, ALTITUDE) sit between the
    /// monitor's, which keep their order.
    pub const STREAMS: [u32; 13] = [
        SYS_STATUS,
        EXTENDED_SYS_STATE,
        BATTERY_STATUS,
        HOME_POSITION,
        EKF_STATUS_REPORT,
        ESTIMATOR_STATUS,
        ALTITUDE,
        SIM_STATE,
        ADSB_VEHICLE,
        VFR_HUD,
        LOCAL_POSITION_NED,
        GLOBAL_POSITION_INT,
        GPS_RAW_INT,
    ];
}

/// Callsign sent in ADSB_VEHICLE for the obstacle.
pub const OBSTACLE_CALLSIGN: &str = "SITLOBS";

/// ENU → degE7, degE7, mm (ellipsoidal height).
fn wgs84(frame: &LocalFrame, enu: &Vector3<f64>) -> (i32, i32, i32) {
    let g = frame.enu_to_geodetic(enu);
    (
        deg_e7(g.lat_rad.to_degrees()),
        deg_e7(g.lon_rad.to_degrees()),
        sat_i32(g.alt_m * 1e3),
    )
}

fn deg_e7(deg: f64) -> i32 {
    sat_i32(deg * 1e7)
}

/// Round and saturate to i32 (casts from f64 saturate; NaN becomes 0).
fn sat_i32(x: f64) -> i32 {
    x.round() as i32
}

fn sat_i16(x: f64) -> i16 {
    x.round() as i16
}

fn sat_u16(x: f64) -> u16 {
    x.round() as u16
}

fn sat_u32(x: f64) -> u32 {
    x.round() as u32
}

/// A finite f32 (0 for NaN or ±∞: never send NaN).
fn fin(x: f64) -> f32 {
    let y = x as f32;
    if y.is_finite() { y } else { 0.0 }
}

/// Specific force m/s² → mG, rounded and saturated.
fn milli_g(x: f64) -> i16 {
    sat_i16(x / G0_M_S2 * 1e3)
}

/// HIGHRES_IMU of `s` at `time_boot_us` (the sample's own time).
pub fn highres_imu(s: &ImuSample, time_boot_us: u64) -> MavMessage {
    use dialect::HighresImuUpdatedFlags as F;
    let f = &s.specific_force_frd_m_s2;
    let w = &s.gyro_frd_rad_s;
    MavMessage::HIGHRES_IMU(dialect::HIGHRES_IMU_DATA {
        time_usec: time_boot_us,
        xacc: fin(f.x),
        yacc: fin(f.y),
        zacc: fin(f.z),
        xgyro: fin(w.x),
        ygyro: fin(w.y),
        zgyro: fin(w.z),
        xmag: 0.0,
        ymag: 0.0,
        zmag: 0.0,
        abs_pressure: fin(s.pressure_pa / 100.0),
        diff_pressure: 0.0,
        pressure_alt: fin(s.pressure_alt_m),
        temperature: fin(s.temperature_c),
        fields_updated: F::HIGHRES_IMU_UPDATED_XACC
            | F::HIGHRES_IMU_UPDATED_YACC
            | F::HIGHRES_IMU_UPDATED_ZACC
            | F::HIGHRES_IMU_UPDATED_XGYRO
            | F::HIGHRES_IMU_UPDATED_YGYRO
            | F::HIGHRES_IMU_UPDATED_ZGYRO
            | F::HIGHRES_IMU_UPDATED_ABS_PRESSURE
            | F::HIGHRES_IMU_UPDATED_PRESSURE_ALT
            | F::HIGHRES_IMU_UPDATED_TEMPERATURE,
        id: 0,
    })
}

/// The scaled IMU values (mG, mrad/s) of `s`: x, y, z acc then gyro.
fn scaled(s: &ImuSample) -> [i16; 6] {
    let f = &s.specific_force_frd_m_s2;
    let w = &s.gyro_frd_rad_s;
    [
        milli_g(f.x),
        milli_g(f.y),
        milli_g(f.z),
        sat_i16(w.x * 1e3),
        sat_i16(w.y * 1e3),
        sat_i16(w.z * 1e3),
    ]
}

/// SCALED_IMU of `s` (mG, mrad/s; no magnetometer; IMU temperature 0 =
/// not provided).
pub fn scaled_imu(s: &ImuSample, time_boot_ms: u32) -> MavMessage {
    let [xacc, yacc, zacc, xgyro, ygyro, zgyro] = scaled(s);
    MavMessage::SCALED_IMU(dialect::SCALED_IMU_DATA {
        time_boot_ms,
        xacc,
        yacc,
        zacc,
        xgyro,
        ygyro,
        zgyro,
        xmag: 0,
        ymag: 0,
        zmag: 0,
        temperature: 0,
    })
}

/// RAW_IMU of `s`: the SCALED_IMU values (mG, mrad/s), as ArduPilot sends it.
pub fn raw_imu(s: &ImuSample, time_boot_us: u64) -> MavMessage {
    let [xacc, yacc, zacc, xgyro, ygyro, zgyro] = scaled(s);
    MavMessage::RAW_IMU(dialect::RAW_IMU_DATA {
        time_usec: time_boot_us,
        xacc,
        yacc,
        zacc,
        xgyro,
        ygyro,
        zgyro,
        xmag: 0,
        ymag: 0,
        zmag: 0,
        id: 0,
        temperature: 0,
    })
}

/// ATTITUDE: the published attitude of `s` with the gyro's body rates.
pub fn attitude(s: &ImuSample, time_boot_ms: u32) -> MavMessage {
    let a = &s.attitude_published;
    let w = &s.gyro_frd_rad_s;
    MavMessage::ATTITUDE(dialect::ATTITUDE_DATA {
        time_boot_ms,
        roll: fin(a.roll_rad),
        pitch: fin(a.pitch_rad),
        yaw: fin(a.yaw_rad),
        rollspeed: fin(w.x),
        pitchspeed: fin(w.y),
        yawspeed: fin(w.z),
    })
}

/// SCALED_PRESSURE of `s`: hPa, no differential sensor, temperature cdegC.
pub fn scaled_pressure(s: &ImuSample, time_boot_ms: u32) -> MavMessage {
    MavMessage::SCALED_PRESSURE(dialect::SCALED_PRESSURE_DATA {
        time_boot_ms,
        press_abs: fin(s.pressure_pa / 100.0),
        press_diff: 0.0,
        temperature: sat_i16(s.temperature_c * 100.0),
        temperature_press_diff: 0,
    })
}

/// Course over ground of an ENU velocity, centidegrees in [0, 36000), or
/// UINT16_MAX (unknown) below 0.1 m/s.
fn course_cdeg(v_enu: &Vector3<f64>) -> u16 {
    let h = v_enu.x.hypot(v_enu.y);
    if h < 0.1 {
        return u16::MAX;
    }
    let deg = v_enu.x.atan2(v_enu.y).to_degrees().rem_euclid(360.0);
    sat_u16(deg * 100.0) % 36000
}

/// GPS_RAW_INT from the receiver's report at `time_boot_us`.
pub fn gps_raw_int(
    obs: &Observation,
    frame: &LocalFrame,
    sigma_m: f64,
    time_boot_us: u64,
) -> MavMessage {
    let g = &obs.gnss;
    let (lat, lon, alt) = wgs84(frame, &g.pos_enu_m);
    let (fix_type, eph, epv, sats, h_acc, v_acc) = match &g.solve {
        Ok(f) => (
            dialect::GpsFixType::GPS_FIX_TYPE_3D_FIX,
            sat_u16(f.hdop * 100.0).min(u16::MAX - 1),
            sat_u16(f.vdop * 100.0).min(u16::MAX - 1),
            u8::try_from(f.sats).unwrap_or(u8::MAX - 1),
            sat_u32(sigma_m * f.hdop * 1e3).max(1),
            sat_u32(sigma_m * f.vdop * 1e3).max(1),
        ),
        Err(_) => (
            dialect::GpsFixType::GPS_FIX_TYPE_NO_FIX,
            u16::MAX,
            u16::MAX,
            u8::try_from(g.sats_visible).unwrap_or(u8::MAX - 1),
            0,
            0,
        ),
    };
    // Ground speed (cm/s) and course over ground (cdeg) of the velocity
    // solution; both "unknown" (UINT16_MAX) without one. The course is sent
    // at any speed (as ArduPilot's GPS driver does): vel = 0 makes it moot.
    let (vel, cog, vel_acc) = match (&g.solve, g.velocity) {
        (Ok(_), Some(v)) => {
            let ve = v.vel_enu_m_s;
            let speed_cm = sat_u16(ve.x.hypot(ve.y) * 100.0).min(u16::MAX - 1);
            let deg = ve.x.atan2(ve.y).to_degrees().rem_euclid(360.0);
            (
                speed_cm,
                sat_u16(deg * 100.0) % 36000,
                sat_u32(v.sigma_h_m_s * 1e3).max(1),
            )
        }
        _ => (u16::MAX, u16::MAX, 0),
    };
    MavMessage::GPS_RAW_INT(dialect::GPS_RAW_INT_DATA {
        time_usec: time_boot_us,
        lat,
        lon,
        alt,
        eph,
        epv,
        vel,
        cog,
        fix_type,
        satellites_visible: sats,
        alt_ellipsoid: alt,
        h_acc,
        v_acc,
        vel_acc,
        hdg_acc: 0,
        yaw: 0,
    })
}

/// The receiver diagnostics sent with each GPS_RAW_INT: `GPS_CHI2` (only
/// with a fix) and `GPS_NSAT` (satellites used, 0 without a fix).
pub fn gps_diagnostics(obs: &Observation, time_boot_ms: u32) -> Vec<MavMessage> {
    let nvf = |name: &str, value: f64| {
        MavMessage::NAMED_VALUE_FLOAT(dialect::NAMED_VALUE_FLOAT_DATA {
            time_boot_ms,
            value: value as f32,
            name: name.into(),
        })
    };
    match &obs.gnss.solve {
        Ok(f) if f.chi2.is_finite() => {
            vec![nvf("GPS_CHI2", f.chi2), nvf("GPS_NSAT", f.sats as f64)]
        }
        Ok(f) => vec![nvf("GPS_NSAT", f.sats as f64)],
        Err(_) => vec![nvf("GPS_NSAT", 0.0)],
    }
}

/// GLOBAL_POSITION_INT from the estimator (whatever its source).
pub fn global_position_int(obs: &Observation, frame: &LocalFrame, time_boot_ms: u32) -> MavMessage {
    let e = &obs.estimator;
    let (lat, lon, alt) = wgs84(frame, &e.pos_enu_m);
    let v = &e.vel_enu_m_s;
    MavMessage::GLOBAL_POSITION_INT(dialect::GLOBAL_POSITION_INT_DATA {
        time_boot_ms,
        lat,
        lon,
        alt,
        relative_alt: sat_i32(e.pos_enu_m.z * 1e3),
        vx: sat_i16(v.y * 100.0),
        vy: sat_i16(v.x * 100.0),
        vz: sat_i16(-v.z * 100.0),
        hdg: course_cdeg(v),
    })
}

/// ADSB_VEHICLE for the obstacle's track (geometric altitude).
pub fn adsb_vehicle(obs: &Observation, frame: &LocalFrame) -> MavMessage {
    use dialect::AdsbFlags as F;
    let t = &obs.obstacle;
    let (lat, lon, alt) = wgs84(frame, &t.pos_enu_m);
    let flags = F::ADSB_FLAGS_VALID_COORDS
        | F::ADSB_FLAGS_VALID_ALTITUDE
        | F::ADSB_FLAGS_VALID_HEADING
        | F::ADSB_FLAGS_VALID_VELOCITY
        | F::ADSB_FLAGS_VALID_CALLSIGN
        | F::ADSB_FLAGS_SIMULATED
        | F::ADSB_FLAGS_VERTICAL_VELOCITY_VALID;
    let mut callsign = [0u8; 9];
    callsign[..OBSTACLE_CALLSIGN.len()].copy_from_slice(OBSTACLE_CALLSIGN.as_bytes());
    MavMessage::ADSB_VEHICLE(dialect::ADSB_VEHICLE_DATA {
        ICAO_address: t.icao_address,
        lat,
        lon,
        altitude: alt,
        heading: sat_u16(t.heading_deg * 100.0) % 36000,
        hor_velocity: sat_u16(t.hor_speed_m_s * 100.0),
        ver_velocity: sat_i16(t.ver_speed_m_s * 100.0),
        flags,
        squawk: 0,
        altitude_type: dialect::AdsbAltitudeType::ADSB_ALTITUDE_TYPE_GEOMETRIC,
        callsign: callsign.into(),
        emitter_type: dialect::AdsbEmitterType::ADSB_EMITTER_TYPE_UAV,
        tslc: 0,
    })
}

/// SIM_STATE: the ground truth. Attitude is level with the yaw along the
/// course; accelerations are the specific force of level flight (z = −g),
/// rates zero. Kept as it was when the sensors came (its bytes must not
/// change): the thrust-tilt attitude is in [`ImuSample::attitude_true`] and
/// ATTITUDE.
pub fn sim_state(obs: &Observation, frame: &LocalFrame) -> MavMessage {
    let t = &obs.truth;
    let g = frame.enu_to_geodetic(&t.pos_enu_m);
    let v = &t.vel_enu_m_s;
    // Yaw clockwise from North; 0 while (nearly) still.
    let yaw = if v.x.hypot(v.y) >= 0.1 {
        let y = v.x.atan2(v.y);
        if y < 0.0 {
            y + std::f64::consts::TAU
        } else {
            y
        }
    } else {
        0.0
    };
    let (s, c) = (yaw / 2.0).sin_cos();
    MavMessage::SIM_STATE(dialect::SIM_STATE_DATA {
        q1: c as f32,
        q2: 0.0,
        q3: 0.0,
        q4: s as f32,
        roll: 0.0,
        pitch: 0.0,
        yaw: yaw as f32,
        xacc: 0.0,
        yacc: 0.0,
        zacc: -9.806_65,
        xgyro: 0.0,
        ygyro: 0.0,
        zgyro: 0.0,
        lat: g.lat_rad.to_degrees() as f32,
        lon: g.lon_rad.to_degrees() as f32,
        alt: g.alt_m as f32,
        std_dev_horz: 0.0,
        std_dev_vert: 0.0,
        vn: v.y as f32,
        ve: v.x as f32,
        vd: (-v.z) as f32,
        lat_int: deg_e7(g.lat_rad.to_degrees()),
        lon_int: deg_e7(g.lon_rad.to_degrees()),
    })
}

/// What SYS_STATUS reports beyond the fixed sensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SysSensors {
    /// The receiver has a 3-D fix this tick (GPS healthy, as ArduPilot).
    pub gps_fix: bool,
    /// An ExternalNav backend is configured (VISO_TYPE ≠ 0): VISION_POSITION
    /// present and enabled.
    pub viso_enabled: bool,
    /// The estimator is fusing the companion's estimates: VISION_POSITION healthy.
    pub viso_healthy: bool,
}

/// SYS_STATUS, with the flags ArduCopter sets for what this SITL has: gyro,
/// accelerometer, barometer, GNSS, AHRS, battery monitor and the pre-arm checks
/// present and enabled, all healthy but GNSS without a fix; VISION_POSITION as
/// `s` says (ArduPilot's AP_VisualOdom); no magnetometer, no RC receiver. A
/// nominal 4S battery (16 V, current and remaining unknown); `errors_comm` =
/// the frames received that did not parse (saturating).
pub fn sys_status(parse_errors: u64, s: SysSensors) -> MavMessage {
    use dialect::MavSysStatusSensor as S;
    let mut present = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | S::MAV_SYS_STATUS_SENSOR_GPS
        | S::MAV_SYS_STATUS_AHRS
        | S::MAV_SYS_STATUS_SENSOR_BATTERY
        | S::MAV_SYS_STATUS_PREARM_CHECK;
    if s.viso_enabled {
        present |= S::MAV_SYS_STATUS_SENSOR_VISION_POSITION;
    }
    let mut health = present;
    if !s.gps_fix {
        health.remove(S::MAV_SYS_STATUS_SENSOR_GPS);
    }
    if !s.viso_healthy {
        health.remove(S::MAV_SYS_STATUS_SENSOR_VISION_POSITION);
    }
    MavMessage::SYS_STATUS(dialect::SYS_STATUS_DATA {
        onboard_control_sensors_present: present,
        onboard_control_sensors_enabled: present,
        onboard_control_sensors_health: health,
        load: 0,
        voltage_battery: 16_000,
        current_battery: -1,
        drop_rate_comm: 0,
        errors_comm: u16::try_from(parse_errors).unwrap_or(u16::MAX),
        errors_count1: 0,
        errors_count2: 0,
        errors_count3: 0,
        errors_count4: 0,
        battery_remaining: -1,
        onboard_control_sensors_present_extended: dialect::MavSysStatusSensorExtended::empty(),
        onboard_control_sensors_enabled_extended: dialect::MavSysStatusSensorExtended::empty(),
        onboard_control_sensors_health_extended: dialect::MavSysStatusSensorExtended::empty(),
    })
}

/// HOME_POSITION: the scenario's home, which is the local ENU origin.
pub fn home_position(frame: &LocalFrame, time_boot_us: u64) -> MavMessage {
    let h = frame.home;
    MavMessage::HOME_POSITION(dialect::HOME_POSITION_DATA {
        latitude: deg_e7(h.lat_rad.to_degrees()),
        longitude: deg_e7(h.lon_rad.to_degrees()),
        altitude: sat_i32(h.alt_m * 1e3),
        x: 0.0,
        y: 0.0,
        z: 0.0,
        q: [1.0, 0.0, 0.0, 0.0],
        approach_x: 0.0,
        approach_y: 0.0,
        approach_z: 0.0,
        time_usec: time_boot_us,
    })
}

/// GPS_GLOBAL_ORIGIN: the local NED origin, which in this SITL is home (as
/// HOME_POSITION's x, y, z = 0 say).
pub fn gps_global_origin(frame: &LocalFrame, time_boot_us: u64) -> MavMessage {
    let h = frame.home;
    MavMessage::GPS_GLOBAL_ORIGIN(dialect::GPS_GLOBAL_ORIGIN_DATA {
        latitude: deg_e7(h.lat_rad.to_degrees()),
        longitude: deg_e7(h.lon_rad.to_degrees()),
        altitude: sat_i32(h.alt_m * 1e3),
        time_usec: time_boot_us,
    })
}

/// EKF_STATUS_REPORT of the estimator stand-in. Flags: attitude, velocities,
/// relative horizontal and absolute vertical position always; absolute
/// horizontal position only while GNSS-aided or fusing a fresh ExternalNav
/// estimate (source set 2), not while dead-reckoning (EKF3 clears
/// `horiz_pos_abs` once its position source times out; `const_pos_mode` only
/// comes later, when it gives up aiding, and this SITL never sets it). Variances are ArduPilot-style
/// test ratios (1 = at the gate): GNSS-aided, the distance between the GNSS
/// fix and the estimate over 3·h_acc (3·v_acc vertically); inertial, the time
/// since the last correction over 60 s (capped at 1).
pub fn ekf_status_report(obs: &Observation, sigma_m: f64) -> MavMessage {
    use dialect::EkfStatusFlags as F;
    let mut flags = F::EKF_ATTITUDE
        | F::EKF_VELOCITY_HORIZ
        | F::EKF_VELOCITY_VERT
        | F::EKF_POS_HORIZ_REL
        | F::EKF_POS_VERT_ABS
        | F::EKF_PRED_POS_HORIZ_REL;
    let (vel, horiz, vert) = match obs.estimator.source {
        Source::Gnss => {
            flags |= F::EKF_POS_HORIZ_ABS | F::EKF_PRED_POS_HORIZ_ABS;
            let d = obs.gnss.pos_enu_m - obs.estimator.pos_enu_m;
            let (hdop, vdop) = match &obs.gnss.solve {
                Ok(f) => (f.hdop, f.vdop),
                Err(_) => (1.0, 1.0),
            };
            let gate_h = (3.0 * sigma_m * hdop).max(1e-3);
            let gate_v = (3.0 * sigma_m * vdop).max(1e-3);
            (
                0.1,
                (d.x.hypot(d.y) / gate_h).min(10.0),
                (d.z.abs() / gate_v).min(10.0),
            )
        }
        // Fusing the companion's ExternalNav estimate: ArduPilot's EKF3 is in
        // AID_ABSOLUTE with a position source, so it reports an absolute horizontal
        // position (`horiz_pos_abs`, `pred_horiz_pos_abs`) as with GNSS.
        Source::Inertial if obs.estimator.aiding == Aiding::ExternalNav => {
            flags |= F::EKF_POS_HORIZ_ABS | F::EKF_PRED_POS_HORIZ_ABS;
            (0.1, 0.1, 0.1)
        }
        Source::Inertial => {
            let r = (obs.inertial.since_correction_s / 60.0).min(1.0);
            (r, r, r)
        }
    };
    MavMessage::EKF_STATUS_REPORT(dialect::EKF_STATUS_REPORT_DATA {
        velocity_variance: vel as f32,
        pos_horiz_variance: horiz as f32,
        pos_vert_variance: vert as f32,
        compass_variance: 0.05,
        terrain_alt_variance: 0.0,
        flags,
        airspeed_variance: 0.0,
    })
}

/// STATUSTEXT (one chunk, at most 50 bytes: longer text is cut at a
/// character boundary).
pub fn statustext(severity: dialect::MavSeverity, text: &str) -> MavMessage {
    let mut cut = text.len().min(50);
    while !text.is_char_boundary(cut) {
        cut -= 1;
    }
    let mut data = [0u8; 50];
    data[..cut].copy_from_slice(&text.as_bytes()[..cut]);
    MavMessage::STATUSTEXT(dialect::STATUSTEXT_DATA {
        severity,
        text: data.into(),
        id: 0,
        chunk_seq: 0,
    })
}

/// COMMAND_ACK for `command` from `(target_system, target_component)`.
pub fn command_ack(
    command: dialect::MavCmd,
    result: dialect::MavResult,
    target_system: u8,
    target_component: u8,
) -> MavMessage {
    MavMessage::COMMAND_ACK(dialect::COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system,
        target_component,
    })
}
