//! The tick's inputs ([`TickInputs`]) and the ONE conversion that builds them from
//! the link's typed telemetry ([`InputConverter::convert`]): WGS84 → local ENU metres
//! about home, the estimator's NED velocity → ENU, the ADS-B track → an obstacle
//! sphere of the protection radius. The daemon, `replay` and `eval` all go through it.

use driftguard_sitl::geo::{Geodetic, LocalFrame};
use nalgebra::Vector3;

use crate::link::vocab::{AdsbVehicle, GlobalPosition, GpsRaw, HomePosition};

/// The position the tick navigates on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NavSource {
    /// The GNSS fix (GPS_RAW_INT).
    Gnss,
    /// The estimator's output (GLOBAL_POSITION_INT), after an `ekf-source` fallback.
    Estimator,
    /// The companion's own filter, rolled back and unaided, after an `extnav`
    /// fallback; never GNSS again until [`crate::monitor::Monitor::resume_gnss`].
    Companion,
}

impl NavSource {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            NavSource::Gnss => "gnss",
            NavSource::Estimator => "estimator",
            NavSource::Companion => "companion",
        }
    }
}

/// The receiver's own integrity numbers for the fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReceiverDiagnostics {
    /// χ² = Σ δ_i²/σ² of the post-fit residuals (sats − 4 degrees of freedom).
    pub chi2: f64,
    /// Satellites used in the fix, N.
    pub sats: usize,
}

/// The GNSS fix of this tick, local ENU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixInput {
    /// Perceived position P̂_t, ENU metres about home.
    pub pos_enu_m: Vector3<f64>,
    /// χ² and satellites, when the source publishes them.
    pub receiver: Option<ReceiverDiagnostics>,
    /// The receiver's horizontal velocity (GPS_RAW_INT `vel` and `cog`), when
    /// it gives both.
    pub velocity: Option<GroundVelocity>,
}

/// A fix's horizontal velocity, local ENU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundVelocity {
    /// (east, north), m/s.
    pub en_m_s: [f64; 2],
    /// 1σ (GPS_RAW_INT `vel_acc`), m/s, when sent.
    pub sigma_m_s: Option<f64>,
}

impl GroundVelocity {
    /// From ground speed and course over ground (deg clockwise from north).
    #[must_use]
    pub fn from_speed_course(speed_m_s: f64, course_deg: f64, sigma_m_s: Option<f64>) -> Self {
        let (s, c) = course_deg.to_radians().sin_cos();
        Self {
            en_m_s: [speed_m_s * s, speed_m_s * c],
            sigma_m_s,
        }
    }
}

/// The obstacle track, local ENU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleInput {
    /// Centre, ENU metres.
    pub pos_enu_m: Vector3<f64>,
    /// Velocity, ENU m/s.
    pub vel_enu_m_s: Vector3<f64>,
    /// Protection radius R, metres (configured: ADS-B carries none).
    pub radius_m: f64,
}

/// The estimator's output, local ENU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorInput {
    /// Position, ENU metres.
    pub pos_enu_m: Vector3<f64>,
    /// Velocity, ENU m/s.
    pub vel_enu_m_s: Vector3<f64>,
}

/// Everything one tick consumes (mavlink-free, SI units, local ENU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickInputs {
    /// The fix; `None` when GPS_RAW_INT has no 3-D fix (the tick is skipped).
    pub fix: Option<FixInput>,
    /// The latest obstacle track; `None` → the virtual obstacle.
    pub obstacle: Option<ObstacleInput>,
    /// The latest estimator output; needed after an `ekf-source` fallback.
    pub estimator: Option<EstimatorInput>,
}

/// Telemetry → [`TickInputs`]: the one conversion, used by the daemon,
/// replay and the evaluation.
///
/// Altitudes: every altitude is taken above mean sea level (GPS_RAW_INT.alt,
/// GLOBAL_POSITION_INT.alt, HOME_POSITION.altitude, ADSB_VEHICLE.altitude)
/// and the local frame's up axis is height above home's MSL altitude
/// (geoid separation is the same at home and over the flight, well below a
/// metre across the arena).
#[derive(Debug, Clone)]
pub struct InputConverter {
    frame: LocalFrame,
    protection_radius_m: f64,
}

impl InputConverter {
    /// A converter about `home` (geodetic; `alt_m` is the MSL altitude of home).
    pub fn new(home: Geodetic, protection_radius_m: f64) -> Self {
        Self {
            frame: LocalFrame::new(home),
            protection_radius_m,
        }
    }

    /// A converter about HOME_POSITION.
    pub fn from_home(home: &HomePosition, protection_radius_m: f64) -> Self {
        Self::new(
            Geodetic::from_deg(home.lat_deg, home.lon_deg, home.alt_msl_m),
            protection_radius_m,
        )
    }

    /// The local frame.
    pub fn frame(&self) -> &LocalFrame {
        &self.frame
    }

    /// The protection radius given to ADS-B tracks, metres.
    pub fn protection_radius_m(&self) -> f64 {
        self.protection_radius_m
    }

    fn enu(&self, lat_deg: f64, lon_deg: f64, alt_m: f64) -> Vector3<f64> {
        self.frame
            .geodetic_to_enu(&Geodetic::from_deg(lat_deg, lon_deg, alt_m))
    }

    /// The tick's inputs from the latest telemetry: this GPS_RAW_INT, the
    /// latest GLOBAL_POSITION_INT and ADSB_VEHICLE if any, and receiver
    /// diagnostics if the source has them. An ADS-B report without valid
    /// coordinates counts as no obstacle; without a valid altitude the
    /// obstacle is put at the fix's height; without a valid velocity it is
    /// taken as stationary.
    pub fn convert(
        &self,
        gps: &GpsRaw,
        estimator: Option<&GlobalPosition>,
        adsb: Option<&AdsbVehicle>,
        receiver: Option<ReceiverDiagnostics>,
    ) -> TickInputs {
        let fix = gps.fix_type.is_3d().then(|| FixInput {
            pos_enu_m: self.enu(gps.lat_deg, gps.lon_deg, gps.alt_msl_m),
            receiver,
            velocity: gps
                .ground_speed_m_s
                .zip(gps.course_deg)
                .map(|(v, c)| GroundVelocity::from_speed_course(v, c, gps.vel_acc_m_s)),
        });
        let estimator = estimator.map(|g| EstimatorInput {
            pos_enu_m: self.enu(g.lat_deg, g.lon_deg, g.alt_msl_m),
            vel_enu_m_s: Vector3::new(g.ve_m_s, g.vn_m_s, -g.vd_m_s),
        });
        let obstacle = adsb.filter(|a| a.coords_valid()).map(|a| {
            let mut pos = self.enu(a.lat_deg, a.lon_deg, a.altitude_m);
            if !a.altitude_valid() {
                pos.z = fix.map_or(0.0, |f| f.pos_enu_m.z);
            }
            let vel = if a.velocity_valid() && a.heading_valid() {
                let (s, c) = a.heading_deg.to_radians().sin_cos();
                Vector3::new(
                    a.hor_velocity_m_s * s,
                    a.hor_velocity_m_s * c,
                    a.ver_velocity_m_s,
                )
            } else {
                Vector3::zeros()
            };
            ObstacleInput {
                pos_enu_m: pos,
                vel_enu_m_s: vel,
                radius_m: self.protection_radius_m,
            }
        });
        TickInputs {
            fix,
            obstacle,
            estimator,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::vocab::FixType;
    use crate::time::VehicleUs;

    fn gps(lat_deg: f64, lon_deg: f64, alt_msl_m: f64, fix_type: FixType) -> GpsRaw {
        GpsRaw::position(
            VehicleUs::from_us(1),
            lat_deg,
            lon_deg,
            alt_msl_m,
            fix_type,
            Some(10),
        )
    }

    #[test]
    fn home_is_the_origin_and_up_is_height_above_home() {
        let conv = InputConverter::new(Geodetic::from_deg(47.0, 8.0, 500.0), 10.0);
        let i = conv.convert(&gps(47.0, 8.0, 520.0, FixType::Fix3d), None, None, None);
        let p = i.fix.map(|f| f.pos_enu_m).unwrap_or_else(Vector3::zeros);
        assert!(p.x.abs() < 1e-6 && p.y.abs() < 1e-6, "{p:?}");
        assert!((p.z - 20.0).abs() < 1e-6, "{p:?}");
        assert!(i.obstacle.is_none() && i.estimator.is_none());
    }

    #[test]
    fn no_3d_fix_no_fix_input() {
        let conv = InputConverter::new(Geodetic::from_deg(47.0, 8.0, 500.0), 10.0);
        let i = conv.convert(&gps(47.0, 8.0, 520.0, FixType::Fix2d), None, None, None);
        assert!(i.fix.is_none());
    }

    #[test]
    fn estimator_velocity_goes_from_ned_to_enu() {
        let conv = InputConverter::new(Geodetic::from_deg(47.0, 8.0, 500.0), 10.0);
        let g = GlobalPosition {
            time_boot_ms: 0,
            lat_deg: 47.0,
            lon_deg: 8.0,
            alt_msl_m: 500.0,
            relative_alt_m: 0.0,
            vn_m_s: 1.0,
            ve_m_s: 2.0,
            vd_m_s: 3.0,
            heading_deg: None,
        };
        let i = conv.convert(&gps(47.0, 8.0, 500.0, FixType::Fix3d), Some(&g), None, None);
        let v = i
            .estimator
            .map(|e| e.vel_enu_m_s)
            .unwrap_or_else(Vector3::zeros);
        assert_eq!(v, Vector3::new(2.0, 1.0, -3.0));
    }
}
