//! A vehicle profile: the `ins` check's noise model, its detector's nominal
//! statistics and the IMU rates it holds at, fitted to one vehicle's own nominal
//! flights (`driftguard calibrate --logs DIR`, [`crate::eval::profile_fit`]).
//!
//! The simulator's table (the model's `detectors.ins`) describes the simulator's
//! sensors: a 50 Hz IMU integrated from clean samples, a 0.1° attitude, a 1 m
//! GNSS. A real vehicle's inertial prediction is an order of magnitude worse
//! (vibration aliased into 25–50 Hz snapshots, attitude errors of degrees, the
//! receiver's lag in manoeuvres), so a check normalised by the simulator's
//! noise cries wolf on it. A profile carries the vehicle's own figures:
//!
//! - `noise`: the companion filter's velocity random walk and the published
//!   attitude's error, the GNSS 1σ the statistic normalises by;
//! - `ins`: the detector on the statistic (μ0, σ0 of the vehicle's nominal
//!   statistic, BOCPD's hazard, τ and warm-up), the aided filter's R and the
//!   shadow design, in the same form as the model's table;
//! - `imu`: the lowest IMU rate the fit saw and the rate below which the check
//!   stands down (a profile fitted on 50 Hz logs says nothing of a 10 Hz IMU:
//!   [`VehicleProfile::check_imu_rate`] refuses it);
//! - `calibration`: what it rests on: the flights and hours, the false alarms
//!   on held-out flights and the 95 % bound they give, the detections.
//!
//! The monitor and `replay` use [`VehicleProfile::shipped_real`] unless told
//! otherwise; `rehearse`, `eval` and the SITL select the simulator's table by
//! the name [`SITL_PROFILE`].

use serde::{Deserialize, Serialize};

use crate::agent::model::InsParams;

/// The format of a profile file this build reads and writes.
pub const PROFILE_FORMAT: u32 = 1;

/// The name that selects the simulator's table (the model's `detectors.ins`).
pub const SITL_PROFILE: &str = "sitl";

/// The name that selects the shipped real-vehicle profile.
pub const REAL_PROFILE: &str = "real";

/// The shipped real-vehicle profile (`fixtures/profiles/real.json`, written by
/// the command it records).
const SHIPPED_REAL: &str = include_str!("../../fixtures/profiles/real.json");

/// A vehicle profile (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleProfile {
    /// [`PROFILE_FORMAT`].
    pub format: u32,
    /// A name for people (shown in the decision log's `started` line).
    pub name: String,
    /// The IMU rates it holds at.
    pub imu: ImuProfile,
    /// The noise model.
    pub noise: NoiseProfile,
    /// The detector, the aided filter's R and the shadow design.
    pub ins: InsParams,
    /// What the fit rests on (absent in a hand-written profile).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<ProfileCalibration>,
}

/// The IMU rates a profile holds at.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuProfile {
    /// The lowest IMU rate among the flights it was fitted on, Hz.
    pub calibrated_min_rate_hz: f64,
    /// The check stands down below this many samples over the last second. A
    /// stream at the calibrated rate losing 30 % of its samples still passes
    /// (the filter integrates what arrives over the longer interval; its
    /// covariance grows with the interval).
    pub min_rate_hz: u32,
}

/// The noise model of the companion filter and the statistic.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseProfile {
    /// The filter's velocity random walk, m/s per √s ([`crate::nav::NavConfig`]).
    pub velocity_random_walk_m_s_sqrt_s: f64,
    /// 1σ of the published roll/pitch error, deg (the filter's initial σ; the
    /// shadows consider `ins.shadows.attitude_tilt_sigma_deg`).
    pub attitude_roll_pitch_sigma_deg: f64,
    /// 1σ of the published yaw error, deg.
    pub attitude_yaw_sigma_deg: f64,
    /// The GNSS horizontal 1σ the statistic normalises by, m.
    pub gnss_sigma_h_m: f64,
    /// The GNSS vertical 1σ, m.
    pub gnss_sigma_v_m: f64,
    /// The GNSS horizontal velocity 1σ per axis (floor, and the value when the
    /// fix sends none), m/s.
    pub gnss_sigma_vel_m_s: f64,
}

/// What a fitted profile rests on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfileCalibration {
    /// The command that wrote it.
    pub command: String,
    /// The logs the noise model and μ0, σ0 were fitted on.
    pub fit_logs: Vec<String>,
    /// The held-out logs the false-alarm rule was checked on.
    pub held_out_logs: Vec<String>,
    /// Hours of 3-D fixes over all of them.
    pub flight_hours: f64,
    /// False alarms over all of them with the chosen profile.
    pub false_alarms: u64,
    /// The 95 % upper bound on the false-alarm rate those hours give, per
    /// flight hour (0 in N h: 3/N, the "rule of three"; k alarms: the
    /// one-sided Poisson bound).
    pub false_alarm_bound_per_hour: f64,
    /// Attacks injected into the fit logs: label, detected within the window,
    /// out of.
    pub detection: Vec<DetectionCount>,
    /// The detection window, s after the onset.
    pub window_s: f64,
}

/// One attack's detections.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectionCount {
    /// The attack, e.g. `const-velocity 2 m/s`.
    pub attack: String,
    /// Runs alarmed within the window.
    pub detected: usize,
    /// Runs.
    pub runs: usize,
}

/// Why a profile cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    /// The file could not be read.
    #[error("vehicle profile {path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Not a profile.
    #[error("vehicle profile {path}: {message}")]
    Parse {
        /// The path.
        path: String,
        /// serde's message.
        message: String,
    },
    /// Written by another format.
    #[error("vehicle profile {path}: format {found}, this build reads format {PROFILE_FORMAT}")]
    Format {
        /// The path.
        path: String,
        /// Its format.
        found: u32,
    },
    /// A value out of range.
    #[error("vehicle profile {path}: {field} = {value} is not a positive finite number")]
    Invalid {
        /// The path.
        path: String,
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The vehicle's IMU is slower than the profile was fitted on.
    #[error(
        "vehicle profile {name}: the IMU runs at {rate_hz:.0} Hz, the profile was fitted at {calibrated_hz:.0} Hz and above (run `driftguard calibrate --logs DIR` on this vehicle's logs)"
    )]
    ImuRate {
        /// The profile's name.
        name: String,
        /// The vehicle's rate.
        rate_hz: f64,
        /// The profile's lowest rate.
        calibrated_hz: f64,
    },
}

impl VehicleProfile {
    /// The shipped real-vehicle profile (embedded; its parse is tested).
    ///
    /// # Errors
    /// [`ProfileError`] only for a build whose embedded file is broken.
    pub fn shipped_real() -> Result<Self, ProfileError> {
        Self::parse(SHIPPED_REAL, "fixtures/profiles/real.json")
    }

    /// A profile from its JSON text; `path` names it in errors.
    ///
    /// # Errors
    /// [`ProfileError`] for malformed JSON, another format or a value out of range.
    pub fn parse(text: &str, path: &str) -> Result<Self, ProfileError> {
        let p: Self = serde_json::from_str(text).map_err(|e| ProfileError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        if p.format != PROFILE_FORMAT {
            return Err(ProfileError::Format {
                path: path.to_owned(),
                found: p.format,
            });
        }
        p.validate(path)?;
        Ok(p)
    }

    /// The profile in `path`.
    ///
    /// # Errors
    /// [`ProfileError`].
    pub fn load(path: &std::path::Path) -> Result<Self, ProfileError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ProfileError::Io {
            path: name.clone(),
            source,
        })?;
        Self::parse(&text, &name)
    }

    fn validate(&self, path: &str) -> Result<(), ProfileError> {
        let n = &self.noise;
        let fields = [
            (
                "noise.velocity_random_walk_m_s_sqrt_s",
                n.velocity_random_walk_m_s_sqrt_s,
            ),
            (
                "noise.attitude_roll_pitch_sigma_deg",
                n.attitude_roll_pitch_sigma_deg,
            ),
            ("noise.attitude_yaw_sigma_deg", n.attitude_yaw_sigma_deg),
            ("noise.gnss_sigma_h_m", n.gnss_sigma_h_m),
            ("noise.gnss_sigma_v_m", n.gnss_sigma_v_m),
            ("noise.gnss_sigma_vel_m_s", n.gnss_sigma_vel_m_s),
            ("ins.sigma0", self.ins.sigma0),
            ("ins.gnss_r_horizontal_m", self.ins.gnss_r_horizontal_m),
            ("ins.gnss_r_vertical_m", self.ins.gnss_r_vertical_m),
            (
                "imu.calibrated_min_rate_hz",
                self.imu.calibrated_min_rate_hz,
            ),
            ("imu.min_rate_hz", f64::from(self.imu.min_rate_hz)),
        ];
        for (field, value) in fields {
            if !(value.is_finite() && value > 0.0) {
                return Err(ProfileError::Invalid {
                    path: path.to_owned(),
                    field,
                    value,
                });
            }
        }
        Ok(())
    }

    /// The profile as pretty JSON (what `calibrate --logs` writes).
    ///
    /// # Errors
    /// serde's, for a non-finite number (JSON has none).
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string_pretty(self).map(|t| t + "\n")
    }

    /// Refuse an IMU slower than 80 % of the slowest rate the profile was fitted
    /// at (its noise model says nothing of a slower one).
    ///
    /// # Errors
    /// [`ProfileError::ImuRate`].
    pub fn check_imu_rate(&self, rate_hz: f64) -> Result<(), ProfileError> {
        if rate_hz < 0.8 * self.imu.calibrated_min_rate_hz {
            return Err(ProfileError::ImuRate {
                name: self.name.clone(),
                rate_hz,
                calibrated_hz: self.imu.calibrated_min_rate_hz,
            });
        }
        Ok(())
    }

    /// The `ins` check's settings under this profile.
    #[must_use]
    pub fn ins_config(&self) -> super::ins::InsConfig {
        let base =
            super::detectors::ins_with_r(self.ins.gnss_r_horizontal_m, self.ins.gnss_r_vertical_m)
                .with_shadows(&self.ins.shadows);
        super::ins::InsConfig {
            min_rate_hz: self.imu.min_rate_hz,
            gnss_sigma_h_m: self.noise.gnss_sigma_h_m,
            gnss_sigma_v_m: self.noise.gnss_sigma_v_m,
            gnss_sigma_vel_m_s: self.noise.gnss_sigma_vel_m_s,
            ..base
        }
    }

    /// The companion filter's settings under this profile (`base` for the rest).
    #[must_use]
    pub fn nav_config(&self, base: crate::nav::NavConfig) -> crate::nav::NavConfig {
        crate::nav::NavConfig {
            velocity_random_walk_m_s_sqrt_s: self.noise.velocity_random_walk_m_s_sqrt_s,
            init_attitude_roll_pitch_sigma_deg: self.noise.attitude_roll_pitch_sigma_deg,
            init_attitude_yaw_sigma_deg: self.noise.attitude_yaw_sigma_deg,
            // A 400 Hz IMU fills the raw buffer four times as fast as the 100 Hz
            // it is sized for by default.
            max_imu_rate_hz: base.max_imu_rate_hz.max(400.0),
            ..base
        }
    }
}

/// The profile a name or a path selects: [`SITL_PROFILE`] gives `None` (the
/// model's table), [`REAL_PROFILE`] the shipped real-vehicle profile, anything
/// else the profile file at that path.
///
/// # Errors
/// [`ProfileError`] for a file that cannot be read or is not a profile.
pub fn select(choice: &str) -> Result<Option<VehicleProfile>, ProfileError> {
    match choice {
        SITL_PROFILE => Ok(None),
        REAL_PROFILE => VehicleProfile::shipped_real().map(Some),
        path => VehicleProfile::load(std::path::Path::new(path)).map(Some),
    }
}

/// The 95 % one-sided upper bound on a Poisson rate from `k` events in `hours`,
/// per hour: 3/N for none (the rule of three, χ²₀.₉₅(2)/2 = 2.996), and for
/// k ≥ 1 the Wilson–Hilferty approximation of χ²₀.₉₅(2k + 2)/2 (within 1 % for
/// k ≥ 1).
#[must_use]
pub fn false_alarm_bound_per_hour(k: u64, hours: f64) -> f64 {
    if hours <= 0.0 {
        return f64::INFINITY;
    }
    let upper = if k == 0 {
        2.995_732
    } else {
        // χ²_p(ν) ≈ ν (1 − 2/(9ν) + z √(2/(9ν)))³, z = 1.644 854 (p = 0.95).
        let nu = 2.0 * k as f64 + 2.0;
        let a = 2.0 / (9.0 * nu);
        0.5 * nu * (1.0 - a + 1.644_854 * a.sqrt()).powi(3)
    };
    upper / hours
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_profile_parses_and_round_trips() {
        let p = VehicleProfile::shipped_real().expect("the shipped profile parses");
        assert_eq!(p.format, PROFILE_FORMAT);
        let again =
            VehicleProfile::parse(&p.to_json().expect("serialises"), "again").expect("round trip");
        assert_eq!(again, p);
    }

    #[test]
    fn a_profile_refuses_a_slower_imu_than_it_was_fitted_on() {
        let mut p = VehicleProfile::shipped_real().expect("the shipped profile parses");
        p.imu.calibrated_min_rate_hz = 50.0;
        assert!(p.check_imu_rate(45.0).is_ok());
        let e = p.check_imu_rate(25.0).expect_err("25 Hz below a 50 Hz fit");
        assert!(e.to_string().contains("25 Hz"), "{e}");
    }

    #[test]
    fn bad_profiles_are_refused_in_one_line() {
        let p = VehicleProfile::shipped_real().expect("the shipped profile parses");
        let mut bad = p.clone();
        bad.noise.gnss_sigma_h_m = f64::NAN;
        let e = VehicleProfile::parse(&bad.to_json().expect("serialises"), "x.json");
        assert!(e.is_err());
        let mut neg = p.clone();
        neg.noise.velocity_random_walk_m_s_sqrt_s = -1.0;
        let e = VehicleProfile::parse(&neg.to_json().expect("serialises"), "x.json")
            .expect_err("negative");
        assert!(
            e.to_string()
                .contains("noise.velocity_random_walk_m_s_sqrt_s"),
            "{e}"
        );
        let mut fmt = p;
        fmt.format = 99;
        let e = VehicleProfile::parse(&fmt.to_json().expect("serialises"), "x.json")
            .expect_err("format");
        assert!(e.to_string().contains("format 99"), "{e}");
        let e = VehicleProfile::parse("{", "x.json").expect_err("json");
        assert!(!e.to_string().contains('\n'), "{e}");
    }

    #[test]
    fn the_false_alarm_bound_is_the_rule_of_three_and_the_poisson_bound() {
        assert!((false_alarm_bound_per_hour(0, 1.0) - 2.996).abs() < 1e-3);
        assert!((false_alarm_bound_per_hour(0, 10.0) - 0.2996).abs() < 1e-4);
        // χ²₀.₉₅(4)/2 = 4.744 (tables).
        assert!((false_alarm_bound_per_hour(1, 1.0) - 4.744).abs() < 0.05);
        // χ²₀.₉₅(12)/2 = 10.513.
        assert!((false_alarm_bound_per_hour(5, 1.0) - 10.513).abs() < 0.1);
    }
}
