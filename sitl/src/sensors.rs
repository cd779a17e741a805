//! The vehicle's own sensors: an IMU (specific force and body rates), the
//! attitude the autopilot's estimator publishes, and a barometer, sampled
//! `n = imu_rate_hz·dt` times per world tick. The spoofer touches none of
//! them (they never read the GNSS): they are what a drag cannot fake.
//! Documented with its sources in `docs/sensors.md`.
//!
//! Frames: the world is ENU; the IMU and MAVLink are body FRD (x forward,
//! y right, z down) and NED. ENU ↔ NED swaps the first two axes and negates
//! the third. Euler angles are MAVLink's ATTITUDE convention: Z-Y-X (yaw,
//! pitch, roll) from NED to body, radians, yaw clockwise from North.
//!
//! **One error model with `[inertial]`.** The accelerometer error is the one
//! [`crate::inertial`] already draws: the per-episode bias b_a (fixed in the
//! level ENU frame) and the per-tick white noise w_k of
//! [`crate::inertial::Inertial::propagate`] (σ = VRW/√dt). The measured
//! specific force for tick k is, in ENU,
//!
//! f_meas = a_k + b_a + w_k − g_enu,  g_enu = (0, 0, −g0),
//!
//! with a_k = (v_k − v_{k−1})/dt the tick's true acceleration (eq 8 jumps the
//! velocity once per tick, so the tick's mean acceleration is all there is).
//! Every sample of tick k carries this same f_meas, rotated into FRD with
//! the TRUE attitude of the tick, so integrating the samples (rotated back,
//! gravity added) reproduces the inertial dead reckoning's velocity at every
//! tick boundary. No draw is added for the accelerometer: the existing
//! streams and every existing result stay byte-identical for a seed. A real
//! strapdown bias is body-fixed and rotates with yaw; this model keeps it
//! level-frame-fixed (the price of sharing the dead reckoning's draws).
//!
//! **Attitude.** A multirotor tilts its thrust to accelerate: the body −z
//! axis lies along the true specific force f_true = a_k − g_enu, the yaw
//! follows the course (NED yaw = π/2 − course, wrapped to (−π, π]), and roll
//! and pitch follow from the thrust direction given the yaw
//! ([`thrust_attitude`]). The published attitude adds a per-episode constant
//! error (roll, pitch, yaw) drawn once from its own stream. The gyro reads
//! the yaw rate of the tick, wrap(ψ_k − ψ_{k−1})/dt about NED down, in body
//! axes (roll and pitch rates are not modelled: the tilt steps once per
//! tick); it has no error of its own.
//!
//! **Barometer.** ISA troposphere pressure (ICAO Doc 7488) at the true
//! height, home altitude + true up (the world has no geoid: the scenario's
//! ellipsoidal height stands in for the altitude), interpolated linearly
//! within the tick as eq 8 moves the vehicle, plus white noise of σ
//! `baro_noise_sigma_hpa` per sample and a linear drift whose rate is drawn
//! once per episode from N(0, `baro_drift_sigma_pa_per_min`²). Temperature
//! is the ISA temperature at that height, without noise.
//!
//! Randomness: the attitude error and the barometer draw from their own
//! streams ([`crate::world::streams::ATTITUDE_ERROR`],
//! [`crate::world::streams::BARO`]), so nothing here shifts another draw.

use crate::rng::{Rng, gaussian};
use crate::vehicle::wrap_pi;
use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;

/// Standard gravity g0, m/s² (the accelerometer's 1 g).
pub const G0_M_S2: f64 = 9.806_65;
/// ISA sea-level pressure, Pa.
pub const ISA_P0_PA: f64 = 101_325.0;
/// ISA sea-level temperature, K.
pub const ISA_T0_K: f64 = 288.15;
/// ISA troposphere lapse rate, K/m.
pub const ISA_LAPSE_K_PER_M: f64 = 0.0065;
/// The troposphere formula's constants: p = P0·(1 − K·h)^E, K = L/T0.
const ISA_K_PER_M: f64 = 2.255_77e-5;
const ISA_EXPONENT: f64 = 5.255_88;
/// The most IMU samples per tick the scenario may ask for (traffic bound).
pub const MAX_IMU_RATE_HZ: f64 = 1_000.0;

/// Sensor settings (the scenario's optional `[sensors]` table; every key
/// optional, defaults and their sources in `docs/sensors.md`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorsConfig {
    /// IMU (and attitude, baro) sample rate, Hz: an integer multiple of 1/dt.
    pub imu_rate_hz: f64,
    /// σ of the published roll and pitch error (per-episode constant), degrees.
    pub attitude_roll_pitch_sigma_deg: f64,
    /// σ of the published yaw error (per-episode constant), degrees.
    pub attitude_yaw_sigma_deg: f64,
    /// σ of the barometer's white noise per sample, hPa.
    pub baro_noise_sigma_hpa: f64,
    /// σ of the per-episode linear barometer drift rate, Pa per minute.
    pub baro_drift_sigma_pa_per_min: f64,
}

impl Default for SensorsConfig {
    fn default() -> Self {
        Self {
            imu_rate_hz: 50.0,
            attitude_roll_pitch_sigma_deg: 0.1,
            attitude_yaw_sigma_deg: 1.0,
            // MS5611 RMS resolution at OSR 1024 (ArduPilot's setting).
            baro_noise_sigma_hpa: 0.027,
            baro_drift_sigma_pa_per_min: 2.0,
        }
    }
}

impl SensorsConfig {
    /// Samples per tick n = imu_rate_hz·dt, if that is a whole number ≥ 1.
    pub fn samples_per_tick(&self, dt_s: f64) -> Option<u32> {
        let n = self.imu_rate_hz * dt_s;
        let r = n.round();
        (n.is_finite() && r >= 1.0 && (n - r).abs() <= 1e-6 * r && r <= MAX_IMU_RATE_HZ)
            .then_some(r as u32)
    }
}

/// Euler angles, MAVLink ATTITUDE convention (Z-Y-X from NED), radians.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Attitude {
    /// Roll φ (right wing down positive), rad.
    pub roll_rad: f64,
    /// Pitch θ (nose up positive), rad.
    pub pitch_rad: f64,
    /// Yaw ψ (clockwise from North), rad in (−π, π].
    pub yaw_rad: f64,
}

impl Attitude {
    /// The rotation body FRD → NED, R = Rz(ψ)·Ry(θ)·Rx(φ).
    pub fn body_to_ned(&self) -> Matrix3<f64> {
        let (sr, cr) = self.roll_rad.sin_cos();
        let (sp, cp) = self.pitch_rad.sin_cos();
        let (sy, cy) = self.yaw_rad.sin_cos();
        Matrix3::new(
            cp * cy,
            sr * sp * cy - cr * sy,
            cr * sp * cy + sr * sy,
            cp * sy,
            sr * sp * sy + cr * cy,
            cr * sp * sy - sr * cy,
            -sp,
            sr * cp,
            cr * cp,
        )
    }
}

/// ENU ↔ NED (the same swap both ways): [`crate::geo::enu_ned_vec`].
pub use crate::geo::enu_ned_vec as enu_ned;

/// MAVLink NED yaw of an ENU course (counter-clockwise from East):
/// π/2 − course, wrapped to (−π, π].
pub fn yaw_of_course(course_rad: f64) -> f64 {
    wrap_pi(std::f64::consts::FRAC_PI_2 - course_rad)
}

/// Roll and pitch that put the body −z (FRD) axis along the specific force
/// `f_ned` (the thrust direction) at yaw `yaw_rad`: with z_b = −f/|f| seen
/// in the yaw-rotated frame, z' = Rz(−ψ)·z_b = (sinθ cosφ, −sinφ, cosθ cosφ).
/// Level below 1e-9 m/s² of specific force (free fall has no thrust axis).
pub fn thrust_attitude(f_ned: &Vector3<f64>, yaw_rad: f64) -> Attitude {
    let norm = f_ned.norm();
    if norm.is_nan() || norm <= 1e-9 || !yaw_rad.is_finite() {
        return Attitude {
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: if yaw_rad.is_finite() { yaw_rad } else { 0.0 },
        };
    }
    let z = -f_ned / norm;
    let (sy, cy) = yaw_rad.sin_cos();
    let zx = cy * z.x + sy * z.y;
    let zy = -sy * z.x + cy * z.y;
    let zz = z.z;
    Attitude {
        roll_rad: (-zy).atan2(zx.hypot(zz)),
        pitch_rad: zx.atan2(zz),
        yaw_rad,
    }
}

/// ISA troposphere pressure at geometric height `h_m` (taken as
/// geopotential), Pa: 101325·(1 − 2.25577e−5·h)^5.25588 (ICAO Doc 7488).
/// Clamped at the formula's end (h = 1/K ≈ 44 km gives 0).
pub fn isa_pressure_pa(h_m: f64) -> f64 {
    ISA_P0_PA * (1.0 - ISA_K_PER_M * h_m).max(0.0).powf(ISA_EXPONENT)
}

/// Pressure altitude of `p_pa` (the inverse of [`isa_pressure_pa`]), m.
pub fn isa_altitude_m(p_pa: f64) -> f64 {
    (1.0 - (p_pa.max(0.0) / ISA_P0_PA).powf(1.0 / ISA_EXPONENT)) / ISA_K_PER_M
}

/// ISA temperature at height `h_m`, °C.
pub fn isa_temperature_c(h_m: f64) -> f64 {
    ISA_T0_K - ISA_LAPSE_K_PER_M * h_m - 273.15
}

/// One IMU / attitude / barometer sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// World time of the sample, s: t_{k−1} + i·dt/n, i = 1..n (the last
    /// one is the tick's fix time t_k).
    pub t_s: f64,
    /// Measured specific force in body FRD, m/s² (at rest, level: z ≈ −g0).
    pub specific_force_frd_m_s2: Vector3<f64>,
    /// Measured body rates p, q, r (FRD), rad/s.
    pub gyro_frd_rad_s: Vector3<f64>,
    /// The true attitude of the tick (thrust tilt, yaw along the course).
    pub attitude_true: Attitude,
    /// What the autopilot's estimator publishes: true + the episode's error.
    pub attitude_published: Attitude,
    /// Measured static pressure, Pa.
    pub pressure_pa: f64,
    /// The ISA pressure at the true height (no noise, no drift), Pa.
    pub pressure_true_pa: f64,
    /// Pressure altitude of the measured pressure (ISA, 1013.25 hPa), m.
    pub pressure_alt_m: f64,
    /// Air temperature (ISA at the true height), °C.
    pub temperature_c: f64,
}

/// What one tick gives the sensors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickInput {
    /// The new step k (≥ 1).
    pub step: u32,
    /// Tick, s.
    pub dt_s: f64,
    /// The tick's true acceleration a_k, ENU m/s².
    pub accel_enu_m_s2: Vector3<f64>,
    /// The inertial bias b_a, ENU m/s².
    pub accel_bias_enu_m_s2: Vector3<f64>,
    /// The inertial white noise w_k of this tick, ENU m/s².
    pub accel_noise_enu_m_s2: Vector3<f64>,
    /// Course before the tick, rad CCW from East.
    pub course_prev_rad: f64,
    /// Course after the tick (of the velocity flown), rad CCW from East.
    pub course_rad: f64,
    /// True up at t_{k−1}, m.
    pub up_prev_m: f64,
    /// The velocity flown over the tick, ENU m/s.
    pub vel_enu_m_s: Vector3<f64>,
}

/// The sensors of one episode: the per-episode errors and the baro stream.
#[derive(Debug, Clone)]
pub struct Sensors {
    cfg: SensorsConfig,
    samples_per_tick: u32,
    home_alt_m: f64,
    attitude_error: Attitude,
    baro_drift_pa_per_s: f64,
    rng_baro: Rng,
}

impl Sensors {
    /// The sensors for `cfg` at tick `dt_s` (n from
    /// [`SensorsConfig::samples_per_tick`], 1 if the scenario did not check
    /// it); draws the attitude error (three Gaussians) from `rng_attitude`
    /// and the baro drift rate (one) from `rng_baro`, which it keeps.
    pub fn new(
        cfg: &SensorsConfig,
        dt_s: f64,
        home_alt_m: f64,
        rng_attitude: &mut Rng,
        mut rng_baro: Rng,
    ) -> Self {
        let rp = cfg.attitude_roll_pitch_sigma_deg.to_radians();
        let y = cfg.attitude_yaw_sigma_deg.to_radians();
        let attitude_error = Attitude {
            roll_rad: gaussian(rng_attitude) * rp,
            pitch_rad: gaussian(rng_attitude) * rp,
            yaw_rad: gaussian(rng_attitude) * y,
        };
        let baro_drift_pa_per_s = gaussian(&mut rng_baro) * cfg.baro_drift_sigma_pa_per_min / 60.0;
        Self {
            cfg: *cfg,
            samples_per_tick: cfg.samples_per_tick(dt_s).unwrap_or(1),
            home_alt_m,
            attitude_error,
            baro_drift_pa_per_s,
            rng_baro,
        }
    }

    /// Samples per tick, n.
    pub fn samples_per_tick(&self) -> u32 {
        self.samples_per_tick
    }

    /// The episode's published-attitude error (roll, pitch, yaw), rad.
    pub fn attitude_error(&self) -> Attitude {
        self.attitude_error
    }

    /// The episode's barometer drift rate, Pa/s.
    pub fn baro_drift_pa_per_s(&self) -> f64 {
        self.baro_drift_pa_per_s
    }

    /// The single sample before the first tick (t = 0, at rest, aligned):
    /// specific force b_a − g (no noise drawn yet), level, yaw along
    /// `course_rad`, at height `up_m`.
    pub fn align(
        &mut self,
        accel_bias_enu_m_s2: &Vector3<f64>,
        course_rad: f64,
        up_m: f64,
        out: &mut Vec<ImuSample>,
    ) {
        out.clear();
        let att = thrust_attitude(&Vector3::new(0.0, 0.0, -G0_M_S2), yaw_of_course(course_rad));
        let f_enu = accel_bias_enu_m_s2 + Vector3::new(0.0, 0.0, G0_M_S2);
        out.push(self.sample(0.0, &f_enu, &att, 0.0, up_m));
    }

    /// The n samples of tick `input.step` into `out` (cleared; no allocation
    /// once `out` has capacity n). Draws n Gaussians from the baro stream.
    pub fn tick(&mut self, input: &TickInput, out: &mut Vec<ImuSample>) {
        out.clear();
        let n = self.samples_per_tick;
        let dt = input.dt_s;
        let g = Vector3::new(0.0, 0.0, G0_M_S2);
        let f_true_enu = input.accel_enu_m_s2 + g;
        let f_meas_enu = f_true_enu + input.accel_bias_enu_m_s2 + input.accel_noise_enu_m_s2;
        let yaw = yaw_of_course(input.course_rad);
        let att = thrust_attitude(&enu_ned(&f_true_enu), yaw);
        let yaw_prev = yaw_of_course(input.course_prev_rad);
        let yaw_rate = if dt > 0.0 {
            wrap_pi(yaw - yaw_prev) / dt
        } else {
            0.0
        };
        let k = u64::from(input.step);
        let first = k.saturating_sub(1) * u64::from(n);
        for i in 1..=n {
            let t_s = if i == n {
                f64::from(input.step) * dt
            } else {
                (first + u64::from(i)) as f64 * dt / f64::from(n)
            };
            let up = input.up_prev_m + input.vel_enu_m_s.z * dt * f64::from(i) / f64::from(n);
            out.push(self.sample(t_s, &f_meas_enu, &att, yaw_rate, up));
        }
    }

    fn sample(
        &mut self,
        t_s: f64,
        f_meas_enu: &Vector3<f64>,
        att: &Attitude,
        yaw_rate_rad_s: f64,
        up_m: f64,
    ) -> ImuSample {
        let r_t = att.body_to_ned().transpose();
        let specific_force_frd_m_s2 = r_t * enu_ned(f_meas_enu);
        let gyro_frd_rad_s = r_t * Vector3::new(0.0, 0.0, yaw_rate_rad_s);
        let e = &self.attitude_error;
        let attitude_published = Attitude {
            roll_rad: att.roll_rad + e.roll_rad,
            pitch_rad: att.pitch_rad + e.pitch_rad,
            yaw_rad: wrap_pi(att.yaw_rad + e.yaw_rad),
        };
        let h = self.home_alt_m + up_m;
        let pressure_true_pa = isa_pressure_pa(h);
        let noise = gaussian(&mut self.rng_baro) * self.cfg.baro_noise_sigma_hpa * 100.0;
        let pressure_pa = (pressure_true_pa + self.baro_drift_pa_per_s * t_s + noise).max(0.0);
        ImuSample {
            t_s,
            specific_force_frd_m_s2,
            gyro_frd_rad_s,
            attitude_true: *att,
            attitude_published,
            pressure_pa,
            pressure_true_pa,
            pressure_alt_m: isa_altitude_m(pressure_pa),
            temperature_c: isa_temperature_c(h),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isa_pressure_at_known_altitudes() {
        assert!((isa_pressure_pa(0.0) - 101_325.0).abs() < 1e-9);
        // ICAO standard atmosphere tables: 898.75 hPa at 1000 m, 794.95 hPa at 2000 m.
        assert!((isa_pressure_pa(1000.0) / 100.0 - 898.75).abs() < 0.05);
        assert!((isa_pressure_pa(2000.0) / 100.0 - 794.95).abs() < 0.05);
        for h in [-200.0, 0.0, 110.0, 3000.0] {
            assert!((isa_altitude_m(isa_pressure_pa(h)) - h).abs() < 1e-6, "{h}");
        }
        assert!((isa_temperature_c(0.0) - 15.0).abs() < 1e-12);
    }

    fn deg(a: f64) -> f64 {
        a.to_degrees()
    }

    #[test]
    fn thrust_tilts_toward_the_acceleration() {
        let g = Vector3::new(0.0, 0.0, -G0_M_S2); // specific force at rest, NED
        let level = thrust_attitude(&g, 0.3);
        assert_eq!((level.roll_rad, level.pitch_rad), (0.0, 0.0));
        // Facing North (yaw 0), accelerating North: nose down.
        let a = thrust_attitude(&(g + Vector3::new(2.0, 0.0, 0.0)), 0.0);
        assert!(a.pitch_rad < 0.0 && a.roll_rad.abs() < 1e-12, "{a:?}");
        assert!((deg(-a.pitch_rad) - deg((2.0 / G0_M_S2).atan())).abs() < 1e-9);
        // Facing North, accelerating East (to the right): right wing down.
        let a = thrust_attitude(&(g + Vector3::new(0.0, 2.0, 0.0)), 0.0);
        assert!(a.roll_rad > 0.0 && a.pitch_rad.abs() < 1e-12, "{a:?}");
        // Facing East (yaw π/2), accelerating South (to the right): roll > 0.
        let a = thrust_attitude(
            &(g + Vector3::new(-2.0, 0.0, 0.0)),
            std::f64::consts::FRAC_PI_2,
        );
        assert!(a.roll_rad > 0.0 && a.pitch_rad.abs() < 1e-12, "{a:?}");
        // Body −z is along the specific force, whatever the tilt.
        let f = Vector3::new(1.5, -3.0, -8.0);
        let a = thrust_attitude(&f, -2.0);
        let zb = a.body_to_ned() * Vector3::new(0.0, 0.0, -1.0);
        assert!((zb - f / f.norm()).norm() < 1e-12, "{zb:?}");
    }

    #[test]
    fn yaw_is_ned_of_the_enu_course() {
        use std::f64::consts::{FRAC_PI_2, PI};
        assert!((yaw_of_course(FRAC_PI_2) - 0.0).abs() < 1e-15); // North
        assert!((yaw_of_course(0.0) - FRAC_PI_2).abs() < 1e-15); // East
        assert!((yaw_of_course(-FRAC_PI_2) - PI).abs() < 1e-15); // South
        assert!((yaw_of_course(PI) + FRAC_PI_2).abs() < 1e-15); // West
    }

    #[test]
    fn samples_per_tick_must_be_whole() {
        let c = |r| SensorsConfig {
            imu_rate_hz: r,
            ..SensorsConfig::default()
        };
        assert_eq!(c(50.0).samples_per_tick(0.2), Some(10));
        assert_eq!(c(5.0).samples_per_tick(0.2), Some(1));
        assert_eq!(c(12.0).samples_per_tick(0.2), None);
        assert_eq!(c(2.0).samples_per_tick(0.2), None);
        assert_eq!(c(f64::NAN).samples_per_tick(0.2), None);
    }
}
