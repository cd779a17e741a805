//! The messages only the PX4 SITL sends (`serve --autopilot px4`): ESTIMATOR_STATUS,
//! ALTITUDE and PX4's AUTOPILOT_VERSION. Every field is set explicitly, as in the
//! parent module.
//!
//! - ESTIMATOR_STATUS: EKF2's solution flags for the estimator stand-in (see
//!   [`estimator_status`]), innovation test ratios as |innovation| / gate (PX4's
//!   EKF2_GPS_P_GATE default, 5 SD), 1-σ accuracies.
//! - ALTITUDE: the barometer's uncorrected altitude as `altitude_monotonic` (what PX4
//!   sends), the estimator's height above the ellipsoid as `altitude_amsl` (the world
//!   has no geoid, see the parent module), above home (the local origin, on the
//!   ground) as `altitude_local`, `altitude_relative` and `altitude_terrain`; no
//!   range finder (`bottom_clearance` −1).
//! - AUTOPILOT_VERSION: [`PX4_VERSION`] as an official release and
//!   [`px4_capabilities`], what this SITL does in PX4's encoding.

use super::{MavMessage, fin, wgs84};
use crate::geo::LocalFrame;
use crate::sensors::ImuSample;
use crate::world::{Aiding, Observation};
use mavlink::dialects::all as dialect;

/// The PX4 release whose MAVLink behaviour the PX4 SITL follows, (major, minor,
/// patch), sent in AUTOPILOT_VERSION.flight_sw_version.
pub const PX4_VERSION: (u8, u8, u8) = (1, 15, 4);

/// The gate of the innovation test ratios, standard deviations (PX4's
/// EKF2_GPS_P_GATE and EKF2_EVP_GATE default, 5).
pub const EKF2_GATE_SD: f64 = 5.0;

/// Growth of the 1-σ horizontal accuracy while dead-reckoning, m/s (a stand-in:
/// the SITL's inertial error grows with the unaided time).
pub const DEAD_RECKONING_ACC_M_S: f64 = 1.0;

/// The capabilities the PX4 SITL advertises: MAVLink 2, the bytewise parameter
/// encoding (PX4's), COMMAND_INT and velocity setpoints by
/// SET_POSITION_TARGET_LOCAL_NED. PX4 also advertises missions, FTP, fences and
/// attitude targets; this SITL implements none of them.
pub fn px4_capabilities() -> dialect::MavProtocolCapability {
    use dialect::MavProtocolCapability as C;
    C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | C::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
}

/// AUTOPILOT_VERSION as the PX4 SITL: [`px4_capabilities`] and [`PX4_VERSION`]
/// (PX4's encoding: major.minor.patch in the top three bytes, the
/// FIRMWARE_VERSION_TYPE in the lowest, 255 = official).
pub fn px4_autopilot_version() -> MavMessage {
    let (major, minor, patch) = PX4_VERSION;
    let sw = u32::from(major) << 24 | u32::from(minor) << 16 | u32::from(patch) << 8 | 255;
    MavMessage::AUTOPILOT_VERSION(dialect::AUTOPILOT_VERSION_DATA {
        capabilities: px4_capabilities(),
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

/// What EKF2's solution rests on, for ESTIMATOR_STATUS.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ekf2Solution {
    /// The horizontal position is valid (aided, or dead-reckoning for at most
    /// EKF2_NOAID_TOUT).
    pub position_valid: bool,
    /// Seconds since the last aiding (0 while aided).
    pub unaided_s: f64,
    /// EKF2_EVP_NOISE, m: the accuracy of a fused external-vision position.
    pub ev_noise_m: f64,
}

/// ESTIMATOR_STATUS of the estimator stand-in at `time_usec`. Flags: attitude,
/// vertical velocity and absolute vertical position (barometer) always; while the
/// horizontal position is valid also horizontal velocity and relative horizontal
/// position (and predicted), and while GNSS or external vision aids it the absolute
/// horizontal position (and predicted); once invalid, constant-position mode (EKF2
/// then holds a synthetic position). Ratios: GNSS, the fix-to-estimate distance over
/// [`EKF2_GATE_SD`]·h_acc (v_acc vertically); external vision 0.1; none while
/// dead-reckoning. Accuracy: σ·HDOP with GNSS, EKF2_EVP_NOISE with external vision,
/// growing by [`DEAD_RECKONING_ACC_M_S`] while dead-reckoning.
pub fn estimator_status(
    obs: &Observation,
    sigma_m: f64,
    s: Ekf2Solution,
    time_usec: u64,
) -> MavMessage {
    use dialect::EstimatorStatusFlags as F;
    let mut flags = F::ESTIMATOR_ATTITUDE | F::ESTIMATOR_VELOCITY_VERT | F::ESTIMATOR_POS_VERT_ABS;
    let aiding = obs.estimator.aiding;
    if s.position_valid {
        flags |= F::ESTIMATOR_VELOCITY_HORIZ
            | F::ESTIMATOR_POS_HORIZ_REL
            | F::ESTIMATOR_PRED_POS_HORIZ_REL;
        if aiding != Aiding::DeadReckoning {
            flags |= F::ESTIMATOR_POS_HORIZ_ABS | F::ESTIMATOR_PRED_POS_HORIZ_ABS;
        }
    } else {
        flags |= F::ESTIMATOR_CONST_POS_MODE;
    }
    let (hdop, vdop) = match &obs.gnss.solve {
        Ok(f) => (f.hdop, f.vdop),
        Err(_) => (1.0, 1.0),
    };
    let (h_acc, v_acc) = ((sigma_m * hdop).max(1e-3), (sigma_m * vdop).max(1e-3));
    let (vel, horiz, vert, acc_h) = match aiding {
        Aiding::Gnss => {
            let d = obs.gnss.pos_enu_m - obs.estimator.pos_enu_m;
            (
                0.1,
                (d.x.hypot(d.y) / (EKF2_GATE_SD * h_acc)).min(10.0),
                (d.z.abs() / (EKF2_GATE_SD * v_acc)).min(10.0),
                h_acc,
            )
        }
        Aiding::ExternalNav => (0.1, 0.1, 0.1, s.ev_noise_m),
        Aiding::DeadReckoning => (
            0.0,
            0.0,
            0.0,
            s.ev_noise_m.max(h_acc) + DEAD_RECKONING_ACC_M_S * s.unaided_s,
        ),
    };
    MavMessage::ESTIMATOR_STATUS(dialect::ESTIMATOR_STATUS_DATA {
        time_usec,
        vel_ratio: vel as f32,
        pos_horiz_ratio: horiz as f32,
        pos_vert_ratio: vert as f32,
        mag_ratio: 0.0,
        hagl_ratio: 0.0,
        tas_ratio: 0.0,
        pos_horiz_accuracy: fin(acc_h),
        pos_vert_accuracy: fin(v_acc),
        flags,
    })
}

/// ALTITUDE from the estimator and the latest IMU / barometer sample (`None`: the
/// monotonic altitude is the estimator's height above home).
pub fn altitude(
    obs: &Observation,
    frame: &LocalFrame,
    last_sample: Option<&ImuSample>,
    time_usec: u64,
) -> MavMessage {
    let z = obs.estimator.pos_enu_m.z;
    let (_, _, alt_mm) = wgs84(frame, &obs.estimator.pos_enu_m);
    MavMessage::ALTITUDE(dialect::ALTITUDE_DATA {
        time_usec,
        altitude_monotonic: fin(last_sample.map_or(z, |s| s.pressure_alt_m)),
        altitude_amsl: fin(f64::from(alt_mm) * 1e-3),
        altitude_local: fin(z),
        altitude_relative: fin(z),
        altitude_terrain: fin(z),
        bottom_clearance: -1.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_autopilot_version_says_1_15_4_official_and_bytewise_params() {
        let MavMessage::AUTOPILOT_VERSION(v) = px4_autopilot_version() else {
            panic!()
        };
        assert_eq!(v.flight_sw_version, 0x010F_04FF);
        use dialect::MavProtocolCapability as C;
        assert!(
            v.capabilities
                .contains(C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
        );
        assert!(
            !v.capabilities
                .contains(C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
        );
    }
}
