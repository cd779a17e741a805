//! The filter's settings: noise densities, initial σ's, measurement floors and
//! the ring buffer's size. Every field names its unit; [`NavConfig::validate`]
//! fails closed on any non-finite or non-positive value.

use super::NavError;

/// Settings of [`super::NavFilter`]. `Default` gives the documented defaults
/// (`docs/nav.md` gives the reason for each).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavConfig {
    /// Velocity random walk density of the accelerometer white noise, m/s per √s
    /// (q_v = VRW², Q_vv = q_v·dt). Default 0.02, the simulator's IMU figure.
    pub velocity_random_walk_m_s_sqrt_s: f64,
    /// Random-walk density of the level-frame accelerometer bias, m/s² per √s.
    /// Default 6e-4: the bias can move by its 0.01 m/s² σ in ≈ 280 s.
    pub accel_bias_random_walk_m_s2_sqrt_s: f64,
    /// Random-walk density of the baro bias, m per √s. Default 0.05 (≈ 1.2 m in
    /// 10 min, the scale of the simulator's slow drift).
    pub baro_bias_random_walk_m_sqrt_s: f64,
    /// 1σ white noise of the baro height, m. Default 1.0 (0.1 hPa ≈ 0.85 m
    /// near sea level, rounded up).
    pub baro_noise_m: f64,
    /// 1σ of the initial velocity when the first fix carries none, m/s. Default 1.0.
    pub init_vel_sigma_m_s: f64,
    /// 1σ of the initial accelerometer bias per axis, m/s². Default 0.01 (the
    /// simulator's turn-on bias σ; take it from the IMU's datasheet otherwise).
    pub init_accel_bias_sigma_m_s2: f64,
    /// 1σ of the initial baro bias, m. Default 3.0.
    pub init_baro_bias_sigma_m: f64,
    /// 1σ of the published roll and pitch error, deg (the autopilot's ATTITUDE
    /// is the filter's attitude; its error is estimated, `docs/nav.md`,
    /// "Attitude error"). Default 0.1, the simulator's grade (a GNSS/INS-class
    /// AHRS, `docs/sensors.md`); take the autopilot's estimator figure otherwise.
    pub init_attitude_roll_pitch_sigma_deg: f64,
    /// 1σ of the published yaw error, deg. Default 1.0 (a magnetometer-aided
    /// heading, the simulator's grade).
    pub init_attitude_yaw_sigma_deg: f64,
    /// Random-walk density of the published attitude's error, deg per √s.
    /// Default 5e-4 (0.03° in an hour): the simulator's error is constant per
    /// flight; a real estimator's wanders slowly with temperature and vibration,
    /// and the walk keeps a long flight learning it.
    pub attitude_error_random_walk_deg_sqrt_s: f64,
    /// Floor on the GNSS horizontal and vertical position 1σ, m. Default 0.5.
    pub gnss_pos_floor_m: f64,
    /// Floor on the GNSS velocity 1σ, m/s. Default 0.05.
    pub gnss_vel_floor_m_s: f64,
    /// Largest IMU interval integrated, s; a longer one is a gap. Default 0.5.
    pub max_imu_dt_s: f64,
    /// 1σ of the vehicle's unseen acceleration over an IMU gap, m/s², per axis:
    /// the filter coasts over a gap at constant velocity, so it widens its
    /// velocity by (a·dt)² and its position by (½a·dt²)² and forgets their
    /// correlation with the biases (what the vehicle did in the gap is no
    /// evidence of the sensor's bias: the next fixes correct the motion, not
    /// the bias). Default 2.0, a multirotor's brisk manoeuvre (the simulator's
    /// agent turns 3 m/s in a few seconds).
    pub gap_accel_sigma_m_s2: f64,
    /// Duration the ring buffers cover at the maximum rates, s. Default 60.
    pub buffer_duration_s: f64,
    /// Highest IMU rate the raw buffer is sized for, Hz. Default 100.
    pub max_imu_rate_hz: f64,
    /// Highest baro rate the raw buffer is sized for, Hz. Default 100.
    pub max_baro_rate_hz: f64,
    /// Highest GNSS rate the state buffer is sized for, Hz. Default 10.
    pub max_gnss_rate_hz: f64,
}

impl Default for NavConfig {
    fn default() -> Self {
        Self {
            velocity_random_walk_m_s_sqrt_s: 0.02,
            accel_bias_random_walk_m_s2_sqrt_s: 6e-4,
            baro_bias_random_walk_m_sqrt_s: 0.05,
            baro_noise_m: 1.0,
            init_vel_sigma_m_s: 1.0,
            init_accel_bias_sigma_m_s2: 0.01,
            init_baro_bias_sigma_m: 3.0,
            init_attitude_roll_pitch_sigma_deg: 0.1,
            init_attitude_yaw_sigma_deg: 1.0,
            attitude_error_random_walk_deg_sqrt_s: 5e-4,
            gnss_pos_floor_m: 0.5,
            gnss_vel_floor_m_s: 0.05,
            max_imu_dt_s: 0.5,
            gap_accel_sigma_m_s2: 2.0,
            buffer_duration_s: 60.0,
            max_imu_rate_hz: 100.0,
            max_baro_rate_hz: 100.0,
            max_gnss_rate_hz: 10.0,
        }
    }
}

impl NavConfig {
    /// Checks every field is finite and positive.
    ///
    /// # Errors
    /// [`NavError::InvalidConfig`] naming the first offending field.
    pub fn validate(&self) -> Result<(), NavError> {
        let fields = [
            (
                "velocity_random_walk_m_s_sqrt_s",
                self.velocity_random_walk_m_s_sqrt_s,
            ),
            (
                "accel_bias_random_walk_m_s2_sqrt_s",
                self.accel_bias_random_walk_m_s2_sqrt_s,
            ),
            (
                "baro_bias_random_walk_m_sqrt_s",
                self.baro_bias_random_walk_m_sqrt_s,
            ),
            ("baro_noise_m", self.baro_noise_m),
            ("init_vel_sigma_m_s", self.init_vel_sigma_m_s),
            (
                "init_accel_bias_sigma_m_s2",
                self.init_accel_bias_sigma_m_s2,
            ),
            ("init_baro_bias_sigma_m", self.init_baro_bias_sigma_m),
            (
                "init_attitude_roll_pitch_sigma_deg",
                self.init_attitude_roll_pitch_sigma_deg,
            ),
            (
                "init_attitude_yaw_sigma_deg",
                self.init_attitude_yaw_sigma_deg,
            ),
            (
                "attitude_error_random_walk_deg_sqrt_s",
                self.attitude_error_random_walk_deg_sqrt_s,
            ),
            ("gnss_pos_floor_m", self.gnss_pos_floor_m),
            ("gnss_vel_floor_m_s", self.gnss_vel_floor_m_s),
            ("max_imu_dt_s", self.max_imu_dt_s),
            ("gap_accel_sigma_m_s2", self.gap_accel_sigma_m_s2),
            ("buffer_duration_s", self.buffer_duration_s),
            ("max_imu_rate_hz", self.max_imu_rate_hz),
            ("max_baro_rate_hz", self.max_baro_rate_hz),
            ("max_gnss_rate_hz", self.max_gnss_rate_hz),
        ];
        for (field, v) in fields {
            if !(v.is_finite() && v > 0.0) {
                return Err(NavError::InvalidConfig { field });
            }
        }
        // A buffer of more than ~10^8 entries is a typo, not a configuration.
        if self.raw_capacity() > 100_000_000 {
            return Err(NavError::InvalidConfig {
                field: "buffer_duration_s",
            });
        }
        Ok(())
    }

    /// Capacity of the raw-sample ring: duration × (IMU + baro rate).
    pub fn raw_capacity(&self) -> usize {
        (self.buffer_duration_s * (self.max_imu_rate_hz + self.max_baro_rate_hz)).ceil() as usize
            + 1
    }

    /// Capacity of the state ring: duration × GNSS rate, plus the initial state.
    pub fn state_capacity(&self) -> usize {
        (self.buffer_duration_s * self.max_gnss_rate_hz).ceil() as usize + 1
    }
}
