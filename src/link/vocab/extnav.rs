//! The companion's estimate as the autopilot's ExternalNav wants it: ODOMETRY's frame
//! conventions, the NED record about the autopilot's origin, the ENU↔NED conversion, and
//! the WGS-84 offsets between latitude/longitude and local metres.

/// MAV_AUTOPILOT_PX4: the HEARTBEAT `autopilot` of a PX4 flight stack.
pub const MAV_AUTOPILOT_PX4: u8 = 12;
/// MAV_CMD_EXTERNAL_POSITION_ESTIMATE id (common.xml).
pub const MAV_CMD_EXTERNAL_POSITION_ESTIMATE: u32 = 43003;

/// Which ODOMETRY frame convention the vehicle's autopilot accepts (README,
/// "Connecting to a real autopilot"). The numbers sent are the same (NED about the
/// origin, velocity NED); only the frame labels and the quaternion differ.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OdometryFrames {
    /// ArduPilot: `frame_id` MAV_FRAME_LOCAL_FRD, `child_frame_id` MAV_FRAME_BODY_FRD
    /// (anything else is dropped by `GCS_MAVLINK::handle_odometry`), the position read
    /// as NED about the EKF origin, the velocity rotated by `q` into NED; `q` = the
    /// identity makes the "body" axes NED, so the NED velocity goes through unrotated.
    ArduPilot,
    /// PX4: `frame_id` = `child_frame_id` = MAV_FRAME_LOCAL_NED (pose and velocity
    /// north-aligned), `q` unknown (NaN in its first element).
    Px4,
}

impl OdometryFrames {
    /// The convention for a vehicle whose HEARTBEAT says `mav_autopilot`: PX4's for
    /// PX4 (12), ArduPilot's for everything else (ArduPilot, our SITL).
    #[must_use]
    pub fn for_autopilot(mav_autopilot: u8) -> Self {
        if mav_autopilot == MAV_AUTOPILOT_PX4 {
            Self::Px4
        } else {
            Self::ArduPilot
        }
    }
}

/// The companion's navigation estimate as the autopilot's ExternalNav source gets it
/// (ODOMETRY): north-east-down about the autopilot's local origin (ArduPilot: the EKF
/// origin; our SITL: home).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExternalNavNed {
    /// Time of the estimate, µs on the tick's time (the vehicle's clock: the fix's
    /// GPS_RAW_INT stamp).
    pub time_us: u64,
    /// Position, NED metres about the origin.
    pub pos_ned_m: [f64; 3],
    /// Velocity, NED m/s.
    pub vel_ned_m_s: [f64; 3],
    /// 1-σ position uncertainty per NED axis, metres.
    pub pos_sigma_ned_m: [f64; 3],
    /// 1-σ velocity uncertainty per NED axis, m/s.
    pub vel_sigma_ned_m_s: [f64; 3],
    /// Incremented at each reset of the estimate (each new ExternalNav stream starts
    /// from a rollback), so the autopilot resets to it instead of fusing a jump.
    pub reset_counter: u8,
}

/// East-north-up → north-east-down (the same axes swapped, up negated): the one
/// conversion, [`driftguard_sitl::geo::enu_ned`].
pub use driftguard_sitl::geo::enu_ned as enu_to_ned;
/// North-east-down → east-north-up (the inverse of [`enu_to_ned`], the same swap).
pub use driftguard_sitl::geo::enu_ned as ned_to_enu;

/// Per-axis σ (no sign): ENU order → NED order.
fn sigma_enu_to_ned(s: [f64; 3]) -> [f64; 3] {
    [s[1], s[0], s[2]]
}

impl ExternalNavNed {
    /// The estimate from ENU about home, placed about the origin with home's own
    /// position in the autopilot's local frame (`home_local_ned_m`, HOME_POSITION's
    /// x, y, z: zero when home is the origin).
    #[must_use]
    pub fn from_enu_about_home(
        time_us: u64,
        pos_enu_m: [f64; 3],
        vel_enu_m_s: [f64; 3],
        pos_sigma_enu_m: [f64; 3],
        vel_sigma_enu_m_s: [f64; 3],
        home_local_ned_m: [f64; 3],
        reset_counter: u8,
    ) -> Self {
        let p = enu_to_ned(pos_enu_m);
        Self {
            time_us,
            pos_ned_m: [
                p[0] + home_local_ned_m[0],
                p[1] + home_local_ned_m[1],
                p[2] + home_local_ned_m[2],
            ],
            vel_ned_m_s: enu_to_ned(vel_enu_m_s),
            pos_sigma_ned_m: sigma_enu_to_ned(pos_sigma_enu_m),
            vel_sigma_ned_m_s: sigma_enu_to_ned(vel_sigma_enu_m_s),
            reset_counter,
        }
    }

    /// The position back in ENU about home (the inverse of [`Self::from_enu_about_home`]).
    #[must_use]
    pub fn pos_enu_about_home(&self, home_local_ned_m: [f64; 3]) -> [f64; 3] {
        ned_to_enu([
            self.pos_ned_m[0] - home_local_ned_m[0],
            self.pos_ned_m[1] - home_local_ned_m[1],
            self.pos_ned_m[2] - home_local_ned_m[2],
        ])
    }

    /// The horizontal 1-σ accuracy MAV_CMD_EXTERNAL_POSITION_ESTIMATE's param3 asks for:
    /// the larger of the north and east σ (ArduPilot sets both horizontal variances
    /// to its square), metres.
    #[must_use]
    pub fn horizontal_sigma_m(&self) -> f64 {
        self.pos_sigma_ned_m[0].max(self.pos_sigma_ned_m[1])
    }
}

/// The tangent-plane offsets between latitude/longitude and north/east metres: the
/// one WGS-84 implementation, [`driftguard_sitl::geo`]'s.
pub use driftguard_sitl::geo::{north_east_m, offset_lat_lon_deg};
