//! The check's settings ([`InsConfig`]) and the shadow design they take from
//! the model's table ([`InsShadowDesign`]).

use crate::nav::AttitudeSigma;

/// Settings of the `ins` check. Defaults are the documented ones (`docs/nav.md`,
/// "The `ins` check").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InsConfig {
    /// W: a shadow's lifetime, µs. Each of the [`InsConfig::shadow_count`] shadows
    /// restarts from the aided filter every W, staggered by W/N, so at any time
    /// one of them started at least W·(N−1)/N before and still holds the evidence
    /// of an onset after it (a restart hands the shadow the aided filter's state,
    /// which has absorbed a drag into its velocity). Default 32 s
    /// ([`InsShadowDesign::DEFAULT`], chosen on calibration seeds:
    /// `docs/measurements.md`, "Longer-lived shadows"; [`InsShadowDesign::LEGACY`]
    /// has 12 s).
    pub window_us: u64,
    /// N: the number of staggered shadows, clamped to 1..=[`MAX_SHADOWS`].
    /// Default 4.
    pub shadow_count: usize,
    /// A shadow's position parts are compared only from this age on, µs
    /// (younger ones carry too little inertial evidence). Default 6 s (its
    /// velocity part from [`Self::velocity_min_age_us`], 1 s: with a GNSS
    /// velocity the statistic is available from `align_us` + 1 s = 7 s, without
    /// from `align_us` + 6 s = 12 s).
    pub min_age_us: u64,
    /// Which of the shadows at least `min_age_us` old the statistic is taken
    /// against. Default [`ShadowCompare::Largest`].
    pub compare: ShadowCompare,
    /// IMU older than this at a tick makes the check unavailable, µs. Default 0.5 s.
    pub stale_us: u64,
    /// Fewer IMU samples than this in the last second makes it unavailable. Default 10.
    pub min_rate_hz: u32,
    /// Aided flight before the first shadow starts, µs (velocity and bias
    /// converge). Default 6 s: the statistic is available from 12 s.
    pub align_us: u64,
    /// 1σ of the GNSS horizontal error assumed in the normalisation, m. Default 1.0.
    pub gnss_sigma_h_m: f64,
    /// 1σ of the GNSS vertical error assumed, m. Default 2.0.
    pub gnss_sigma_v_m: f64,
    /// 1σ the aided filter gives each fix (horizontal), m. Default 1.0; the
    /// model's table gives the R it was calibrated with
    /// ([`crate::monitor::ins_config`]). The looser it is, the more slowly a slow
    /// drag is absorbed into the reference the shadows restart from (the
    /// filter's velocity bandwidth falls with R).
    pub aiding_sigma_h_m: f64,
    /// 1σ the aided filter gives each fix (vertical), m. Default 4.0.
    pub aiding_sigma_v_m: f64,
    /// 1σ of the published roll and pitch error the shadows' covariance
    /// considers, rad (0 = not considered). A constant attitude error δθ
    /// turns the specific force into an acceleration error δθ × f; the level
    /// part (δθ × g) is learnt by the aided filter's bias before a restart, so
    /// the shadow's position error is δθ × G with G = ∬ (f − g_up) dt², the
    /// manoeuvre's double-integrated specific force since the restart
    /// (Groves, *Principles of GNSS, Inertial, and Multisensor Integrated
    /// Navigation Systems*, 2nd ed., §14.2.4, the attitude-error coupling of
    /// the navigation-frame error equations; held here as a consider state).
    pub attitude_tilt_sigma_rad: f64,
    /// 1σ of the published yaw error considered likewise, rad (0 = not
    /// considered): the heading error turns a horizontal manoeuvre's f_h into
    /// an error |f_h|·δψ across it.
    pub attitude_yaw_sigma_rad: f64,
    /// Whether the fix's horizontal velocity, when it has one, aids the filter
    /// and enters the statistic (its own part, see [`super::InsCheck`]). From
    /// [`InsShadowDesign::gnss_velocity`]; default true.
    pub gnss_velocity: bool,
    /// 1σ of the GNSS horizontal velocity assumed, per axis, m/s: the floor of
    /// the fix's `vel_acc`, and its value when the fix sends none. Default 0.1.
    pub gnss_sigma_vel_m_s: f64,
    /// M, the fixes whose velocity residuals are averaged in the velocity part
    /// (1..=[`MAX_VELOCITY_WINDOW`]). From [`InsShadowDesign::velocity_window`].
    pub velocity_window: usize,
    /// The age from which a shadow's velocity part is compared, µs (its
    /// position parts from `min_age_us`). From
    /// [`InsShadowDesign::velocity_min_age_s`] (None: `min_age_us`).
    pub velocity_min_age_us: u64,
}

impl Default for InsConfig {
    /// The documented defaults with [`InsShadowDesign::DEFAULT`].
    fn default() -> Self {
        Self {
            window_us: 0,
            shadow_count: 0,
            min_age_us: 0,
            compare: ShadowCompare::Largest,
            stale_us: 500_000,
            min_rate_hz: 10,
            align_us: 6_000_000,
            gnss_sigma_h_m: 1.0,
            gnss_sigma_v_m: 2.0,
            aiding_sigma_h_m: 1.0,
            aiding_sigma_v_m: 4.0,
            attitude_tilt_sigma_rad: 0.0,
            attitude_yaw_sigma_rad: 0.0,
            gnss_velocity: false,
            gnss_sigma_vel_m_s: 0.1,
            velocity_window: 1,
            velocity_min_age_us: 0,
        }
        .with_shadows(&InsShadowDesign::DEFAULT)
    }
}

impl InsConfig {
    /// N: [`Self::shadow_count`] clamped to 1..=[`MAX_SHADOWS`].
    #[must_use]
    pub fn shadows(&self) -> usize {
        self.shadow_count.clamp(1, MAX_SHADOWS)
    }

    /// The published attitude's σ the shadows' covariance considers.
    #[must_use]
    pub fn attitude_sigma(&self) -> AttitudeSigma {
        AttitudeSigma {
            tilt_rad: self.attitude_tilt_sigma_rad,
            yaw_rad: self.attitude_yaw_sigma_rad,
        }
    }

    /// These settings with the shadows of `d`.
    #[must_use]
    pub fn with_shadows(self, d: &InsShadowDesign) -> Self {
        let us = |s: f64| (s * 1e6).round().max(0.0) as u64;
        Self {
            window_us: us(d.window_s),
            shadow_count: d.count,
            min_age_us: us(d.min_age_s),
            compare: d.compare,
            attitude_tilt_sigma_rad: d.attitude_tilt_sigma_deg.to_radians(),
            attitude_yaw_sigma_rad: d.attitude_yaw_sigma_deg.to_radians(),
            gnss_velocity: d.gnss_velocity,
            velocity_window: d.velocity_window as usize,
            velocity_min_age_us: us(d.velocity_min_age_s.unwrap_or(d.min_age_s)),
            ..self
        }
    }
}

pub use crate::agent::model::{InsShadowDesign, ShadowCompare};

/// The most shadows [`InsConfig::shadow_count`] may ask for (a fixed array: no
/// allocation on the tick).
pub const MAX_SHADOWS: usize = 8;

/// The most fixes [`InsConfig::velocity_window`] may average (a fixed array
/// per shadow).
pub const MAX_VELOCITY_WINDOW: usize = 16;
