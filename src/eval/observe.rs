//! The evaluation's adapter from the in-process world: a simulator
//! [`Observation`] becomes the telemetry the SITL would put on the wire (quantised as
//! MAVLink carries it), so that the in-process and the UDP paths share every step
//! after the wire ([`crate::monitor::InputConverter::convert`] onwards).

use crate::time::VehicleUs;
use driftguard_sitl::geo::LocalFrame;
use driftguard_sitl::world::Observation;

use driftguard_sitl::sensors::ImuSample as WorldImu;

use crate::link::vocab::{AdsbVehicle, FixType, GlobalPosition, GpsRaw};
use crate::monitor::ReceiverDiagnostics;
use crate::nav::{BaroSample, ImuSample};

/// Push one tick's world sensor samples into `monitor` as the daemon does at its
/// default stream rates: every sample's IMU (HIGHRES_IMU) and its pressure
/// (SCALED_PRESSURE, which the daemon requests at the IMU's rate, 50 Hz:
/// `DEFAULT_INERTIAL_HZ` in `src/config.rs`), oldest first: every pressure, as the
/// daemon takes them (pushing every 5th, 10 Hz, makes the in-process `ins`
/// statistic differ from `rehearse`'s by up to 0.3 on the same seed;
/// `tests/e2e_rehearse.rs` checks the two agree).
pub fn push_world_samples(monitor: &mut crate::monitor::Monitor, samples: &[WorldImu]) {
    for s in samples {
        monitor.push_imu(imu_from_world(s));
        monitor.push_baro(baro_from_world(s));
    }
}

fn f32q(x: f64) -> f64 {
    f64::from(x as f32)
}

/// One world IMU sample as the monitor gets it from HIGHRES_IMU + ATTITUDE
/// (float32 on the wire): the measured specific force and the PUBLISHED attitude
/// (the autopilot's estimate, with the episode's error), never the true one.
pub fn imu_from_world(s: &WorldImu) -> ImuSample {
    let f = s.specific_force_frd_m_s2;
    ImuSample {
        t_us: (s.t_s * 1e6).round().max(0.0) as u64,
        specific_force_frd_m_s2: nalgebra::Vector3::new(f32q(f.x), f32q(f.y), f32q(f.z)),
        roll_rad: f32q(s.attitude_published.roll_rad),
        pitch_rad: f32q(s.attitude_published.pitch_rad),
        yaw_rad: f32q(s.attitude_published.yaw_rad),
    }
}

/// The measured static pressure of a world IMU sample as SCALED_PRESSURE carries
/// it (float32 hPa).
pub fn baro_from_world(s: &WorldImu) -> BaroSample {
    BaroSample {
        t_us: (s.t_s * 1e6).round().max(0.0) as u64,
        pressure_hpa: f32q(s.pressure_pa / 100.0),
    }
}

/// The telemetry an in-process world observation stands for (what the
/// SITL would put on the wire), to go through [`crate::monitor::InputConverter::convert`].
#[derive(Debug, Clone, PartialEq)]
pub struct ObservedTelemetry {
    /// GPS_RAW_INT.
    pub gps: GpsRaw,
    /// GLOBAL_POSITION_INT.
    pub global: GlobalPosition,
    /// ADSB_VEHICLE.
    pub adsb: AdsbVehicle,
    /// The receiver's χ² and satellites (None when this tick's solve failed).
    pub receiver: Option<ReceiverDiagnostics>,
    /// The tick's time, µs.
    pub time_us: u64,
}

fn q_deg_e7(x: f64) -> f64 {
    (x * 1e7).round() / 1e7
}
fn q_mm(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}
fn q_cm(x: f64) -> f64 {
    (x * 1e2).round() / 1e2
}

/// A world observation as telemetry, quantised as MAVLink carries it
/// (degE7, mm, cm/s, centidegrees), with the frame's home altitude as MSL.
/// GPS_RAW_INT reports NO_FIX when this tick's solve failed (the world
/// holds the last good fix; a real receiver reports no fix).
pub fn telemetry_from_observation(obs: &Observation, frame: &LocalFrame) -> ObservedTelemetry {
    let time_us = (obs.t_s * 1e6).round().max(0.0) as u64;
    let fix_geo = frame.enu_to_geodetic(&obs.gnss.pos_enu_m);
    let (fix_type, receiver, sats) = match &obs.gnss.solve {
        Ok(f) => (
            FixType::Fix3d,
            Some(ReceiverDiagnostics {
                chi2: f.chi2,
                sats: f.sats,
            }),
            Some(f.sats.min(255) as u8),
        ),
        Err(_) => (FixType::NoFix, None, None),
    };
    let mut gps = GpsRaw::position(
        VehicleUs::from_us(time_us),
        q_deg_e7(fix_geo.lat_rad.to_degrees()),
        q_deg_e7(fix_geo.lon_rad.to_degrees()),
        q_mm(fix_geo.alt_m),
        fix_type,
        sats,
    );
    // The velocity solution as GPS_RAW_INT carries it (`driftguard-sitl`'s
    // encoder and the link's decoder: cm/s, cdeg, mm/s, the same arithmetic).
    if let (Ok(_), Some(v)) = (&obs.gnss.solve, obs.gnss.velocity) {
        let ve = v.vel_enu_m_s;
        let speed_cm = ((ve.x.hypot(ve.y) * 100.0).round() as u16).min(u16::MAX - 1);
        let cog_cdeg =
            ((ve.x.atan2(ve.y).to_degrees().rem_euclid(360.0) * 100.0).round() as u16) % 36000;
        let acc_mm = ((v.sigma_h_m_s * 1e3).round() as u32).max(1);
        gps.ground_speed_m_s = Some(f64::from(speed_cm) * 1e-2);
        gps.course_deg = Some(f64::from(cog_cdeg) * 1e-2);
        gps.vel_acc_m_s = Some(f64::from(acc_mm) * 1e-3);
    }
    let est_geo = frame.enu_to_geodetic(&obs.estimator.pos_enu_m);
    let v = obs.estimator.vel_enu_m_s;
    let global = GlobalPosition {
        time_boot_ms: (time_us / 1000).min(u64::from(u32::MAX)) as u32,
        lat_deg: q_deg_e7(est_geo.lat_rad.to_degrees()),
        lon_deg: q_deg_e7(est_geo.lon_rad.to_degrees()),
        alt_msl_m: q_mm(est_geo.alt_m),
        relative_alt_m: q_mm(est_geo.alt_m - frame.home.alt_m),
        vn_m_s: q_cm(v.y),
        ve_m_s: q_cm(v.x),
        vd_m_s: q_cm(-v.z),
        heading_deg: None,
    };
    let t = &obs.obstacle;
    let ob_geo = frame.enu_to_geodetic(&t.pos_enu_m);
    let adsb = AdsbVehicle {
        icao_address: t.icao_address,
        lat_deg: q_deg_e7(ob_geo.lat_rad.to_degrees()),
        lon_deg: q_deg_e7(ob_geo.lon_rad.to_degrees()),
        altitude_m: q_mm(ob_geo.alt_m),
        altitude_geometric: true,
        heading_deg: (t.heading_deg * 100.0).round() / 100.0,
        hor_velocity_m_s: q_cm(t.hor_speed_m_s),
        ver_velocity_m_s: q_cm(t.ver_speed_m_s),
        flags: 1 | 2 | 4 | 8,
        callsign: String::new(),
        squawk: 0,
        tslc_s: 0,
    };
    ObservedTelemetry {
        gps,
        global,
        adsb,
        receiver,
        time_us,
    }
}
