//! The messages a ground station or a companion library (MAVSDK, QGroundControl,
//! MAVProxy) asks an ArduCopter for beyond what driftguard's monitor reads:
//! AUTOPILOT_VERSION, EXTENDED_SYS_STATE, BATTERY_STATUS, LOCAL_POSITION_NED,
//! ATTITUDE_QUATERNION, VFR_HUD, MESSAGE_INTERVAL and PARAM_VALUE. Every field is set
//! explicitly, as in the parent module; none of these is sent unless asked for.
//!
//! - AUTOPILOT_VERSION: [`CAPABILITIES`] (what this SITL really does, a subset of
//!   ArduCopter's `GCS_MAVLINK_Copter::capabilities`), the ArduCopter release whose
//!   MAVLink behaviour it follows ([`ARDUCOPTER_VERSION`]), no board, vendor or uid.
//! - EXTENDED_SYS_STATE: landed state as ArduCopter's `landed_state()` reports it
//!   (on the ground, landing, taking off, in the air); VTOL state undefined.
//! - BATTERY_STATUS: the nominal 4S pack SYS_STATUS reports (16 V in four 4 V
//!   cells), current, consumption and remaining unknown.
//! - LOCAL_POSITION_NED: the estimator about home (the EKF origin), NED.
//! - ATTITUDE_QUATERNION: an IMU sample's published attitude (the one ATTITUDE
//!   carries) as a quaternion [w, x, y, z], with the gyro's body rates.
//! - VFR_HUD: ground speed and climb of the estimator (no wind: airspeed = ground
//!   speed), heading of the published attitude in whole degrees [0, 360), the
//!   altitude above mean sea level (ellipsoidal, see the parent module), and the
//!   hover throttle [`HOVER_THROTTLE_PCT`] while armed.

use super::{MavMessage, fin, sat_i32, wgs84};
use crate::geo::LocalFrame;
use crate::sensors::ImuSample;
use crate::world::Observation;
use mavlink::dialects::all as dialect;
use nalgebra::UnitQuaternion;

/// The ArduCopter release whose MAVLink behaviour the SITL follows, (major,
/// minor, patch): AUTOPILOT_VERSION.flight_sw_version says it, as an official
/// release (FIRMWARE_VERSION_TYPE_OFFICIAL), so that a client picks ArduPilot 4.x
/// behaviour (MAVSDK and QGroundControl read it).
pub const ARDUCOPTER_VERSION: (u8, u8, u8) = (4, 5, 7);

/// VFR_HUD.throttle while armed, %: a copter hovering near its hover throttle.
pub const HOVER_THROTTLE_PCT: u16 = 50;

/// The capabilities AUTOPILOT_VERSION advertises: MAVLink 2, the float parameter
/// protocol (values as floats cast from their type, ArduPilot's encoding: the
/// legacy PARAM_FLOAT bit ArduPilot sets, and PARAM_ENCODE_C_CAST, its current
/// name), COMMAND_INT, and velocity setpoints by SET_POSITION_TARGET_LOCAL_NED. ArduCopter
/// also advertises missions, FTP, SET_POSITION_TARGET_GLOBAL_INT, attitude targets,
/// flight termination and compass calibration; this SITL implements none of them, so
/// it does not claim them.
#[allow(deprecated)] // PARAM_FLOAT: what ArduPilot and older clients use
pub fn capabilities() -> dialect::MavProtocolCapability {
    use dialect::MavProtocolCapability as C;
    C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | C::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | C::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
}

/// The advertised capabilities' bits (see [`capabilities`]).
pub const CAPABILITIES: u64 = 8192 | 2 | 131_072 | 8 | 128;

/// AUTOPILOT_VERSION: [`capabilities`] and [`ARDUCOPTER_VERSION`].
pub fn autopilot_version() -> MavMessage {
    let (major, minor, patch) = ARDUCOPTER_VERSION;
    // ArduPilot's encoding: major.minor.patch in the top three bytes, the
    // FIRMWARE_VERSION_TYPE in the lowest (255 = official).
    let sw = u32::from(major) << 24 | u32::from(minor) << 16 | u32::from(patch) << 8 | 255;
    MavMessage::AUTOPILOT_VERSION(dialect::AUTOPILOT_VERSION_DATA {
        capabilities: capabilities(),
        uid: 0,
        flight_sw_version: sw,
        middleware_sw_version: 0,
        os_sw_version: 0,
        board_version: 0,
        vendor_id: 0,
        product_id: 0,
        flight_custom_version: [0; 8],
        middleware_custom_version: [0; 8],
        os_custom_version: [0; 8],
        uid2: [0; 18],
    })
}

/// EXTENDED_SYS_STATE with `landed`.
pub fn extended_sys_state(landed: dialect::MavLandedState) -> MavMessage {
    MavMessage::EXTENDED_SYS_STATE(dialect::EXTENDED_SYS_STATE_DATA {
        vtol_state: dialect::MavVtolState::MAV_VTOL_STATE_UNDEFINED,
        landed_state: landed,
    })
}

/// BATTERY_STATUS of the nominal 4S pack (16 V as four 4.000 V cells; the other
/// cells UINT16_MAX = absent; temperature INT16_MAX = unknown; current, consumption,
/// energy and remaining −1 = unknown).
pub fn battery_status() -> MavMessage {
    let mut voltages = [u16::MAX; 10];
    voltages[..4].fill(4_000);
    MavMessage::BATTERY_STATUS(dialect::BATTERY_STATUS_DATA {
        current_consumed: -1,
        energy_consumed: -1,
        temperature: i16::MAX,
        voltages,
        current_battery: -1,
        id: 0,
        battery_function: dialect::MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
        mavtype: dialect::MavBatteryType::MAV_BATTERY_TYPE_LIPO,
        battery_remaining: -1,
        time_remaining: 0,
        charge_state: dialect::MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
        voltages_ext: [0; 4],
        mode: dialect::MavBatteryMode::MAV_BATTERY_MODE_UNKNOWN,
        fault_bitmask: dialect::MavBatteryFault::empty(),
    })
}

/// LOCAL_POSITION_NED: the estimator (whatever its source) about home, NED.
pub fn local_position_ned(obs: &Observation, time_boot_ms: u32) -> MavMessage {
    let p = &obs.estimator.pos_enu_m;
    let v = &obs.estimator.vel_enu_m_s;
    MavMessage::LOCAL_POSITION_NED(dialect::LOCAL_POSITION_NED_DATA {
        time_boot_ms,
        x: fin(p.y),
        y: fin(p.x),
        z: fin(-p.z),
        vx: fin(v.y),
        vy: fin(v.x),
        vz: fin(-v.z),
    })
}

/// ATTITUDE_QUATERNION of IMU sample `s`: the published attitude (roll, pitch,
/// yaw of the NED → FRD rotation) as [w, x, y, z], the gyro's rates; no
/// representation offset (the identity).
pub fn attitude_quaternion(s: &ImuSample, time_boot_ms: u32) -> MavMessage {
    let a = &s.attitude_published;
    let q = UnitQuaternion::from_euler_angles(a.roll_rad, a.pitch_rad, a.yaw_rad);
    let w = &s.gyro_frd_rad_s;
    MavMessage::ATTITUDE_QUATERNION(dialect::ATTITUDE_QUATERNION_DATA {
        time_boot_ms,
        q1: fin(q.w),
        q2: fin(q.i),
        q3: fin(q.j),
        q4: fin(q.k),
        rollspeed: fin(w.x),
        pitchspeed: fin(w.y),
        yawspeed: fin(w.z),
        repr_offset_q: [0.0; 4],
    })
}

/// VFR_HUD from the estimator and the latest IMU sample (`None`: heading 0).
pub fn vfr_hud(
    obs: &Observation,
    frame: &LocalFrame,
    last_sample: Option<&ImuSample>,
    armed: bool,
) -> MavMessage {
    let v = &obs.estimator.vel_enu_m_s;
    let speed = v.x.hypot(v.y);
    let (_, _, alt_mm) = wgs84(frame, &obs.estimator.pos_enu_m);
    let heading = last_sample.map_or(0, |s| {
        let deg = s.attitude_published.yaw_rad.to_degrees().rem_euclid(360.0);
        sat_i32(deg.floor()).clamp(0, 359)
    });
    MavMessage::VFR_HUD(dialect::VFR_HUD_DATA {
        airspeed: fin(speed),
        groundspeed: fin(speed),
        alt: fin(f64::from(alt_mm) * 1e-3),
        climb: fin(v.z),
        heading: i16::try_from(heading).unwrap_or(0),
        throttle: if armed { HOVER_THROTTLE_PCT } else { 0 },
    })
}

/// MESSAGE_INTERVAL: `interval_us` of message `message_id` (−1 = not sent, 0 =
/// not available), the answer to MAV_CMD_GET_MESSAGE_INTERVAL.
pub fn message_interval(message_id: u16, interval_us: i32) -> MavMessage {
    MavMessage::MESSAGE_INTERVAL(dialect::MESSAGE_INTERVAL_DATA {
        interval_us,
        message_id,
    })
}

/// PARAM_VALUE `name` = `value` of `param_type`; `index` None is ArduPilot's −1
/// (UINT16_MAX on the wire: the answer to a read by name or to a PARAM_SET).
pub fn param_value(
    name: &str,
    value: f32,
    param_type: dialect::MavParamType,
    count: u16,
    index: Option<u16>,
) -> MavMessage {
    let mut id = [0u8; 16];
    let n = name.len().min(16);
    id[..n].copy_from_slice(&name.as_bytes()[..n]);
    MavMessage::PARAM_VALUE(dialect::PARAM_VALUE_DATA {
        param_value: value,
        param_count: count,
        param_index: index.unwrap_or(u16::MAX),
        param_id: id.into(),
        param_type,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capability_bits_match_the_dialect() {
        assert_eq!(capabilities().bits(), CAPABILITIES);
    }

    #[test]
    fn autopilot_version_says_arducopter_4_5_7_official() {
        let MavMessage::AUTOPILOT_VERSION(v) = autopilot_version() else {
            panic!()
        };
        assert_eq!(v.flight_sw_version, 0x0405_07FF);
        assert!(
            v.capabilities
                .contains(dialect::MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        );
    }

    #[test]
    fn param_value_names_are_nul_padded_and_minus_one_is_u16_max() {
        let m = param_value(
            "EK3_SRC2_POSXY",
            6.0,
            dialect::MavParamType::MAV_PARAM_TYPE_INT8,
            40,
            None,
        );
        let MavMessage::PARAM_VALUE(p) = m else {
            panic!()
        };
        assert_eq!(p.param_id.to_str().unwrap(), "EK3_SRC2_POSXY");
        assert_eq!((p.param_index, p.param_count), (u16::MAX, 40));
    }
}
