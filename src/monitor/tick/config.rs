//! The tick's settings ([`TickConfig`]), who flies ([`Mode`]) and the errors of
//! building a monitor ([`TickError`]).

use driftguard_sitl::scenario::Scenario;
use nalgebra::Vector3;

use crate::agent::StateScale;

/// Who flies the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The agent flies: the flow-field velocity is the setpoint.
    Fly,
    /// The autopilot flies; the actor's velocity is only proposed and scored.
    Watch,
}

impl Mode {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Fly => "fly",
            Mode::Watch => "watch",
        }
    }
}

/// Errors building a [`super::Monitor`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TickError {
    /// No detector was configured.
    #[error("monitor: at least one detector is needed")]
    NoDetectors,
    /// The primary detector index is out of range.
    #[error("monitor: primary detector {index} does not exist ({count} configured)")]
    PrimaryOutOfRange {
        /// The index asked for.
        index: usize,
        /// How many detectors there are.
        count: usize,
    },
    /// A configuration value is not finite or out of its domain.
    #[error("monitor: {name} = {value} is invalid ({requirement})")]
    InvalidConfig {
        /// Field name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        requirement: &'static str,
    },
}

/// The tick's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickConfig {
    /// Fly or watch.
    pub mode: Mode,
    /// Goal G, ENU metres.
    pub goal_enu_m: Vector3<f64>,
    /// Cruise speed C of the flow field, m/s.
    pub cruise_speed_m_s: f64,
    /// Speed the setpoint is clipped to, m/s.
    pub speed_limit_m_s: f64,
    /// Φ's scaling (the model's).
    pub state_scale: StateScale,
    /// Distance of the virtual obstacle behind the vehicle when there is no
    /// ADS-B track, metres.
    pub virtual_obstacle_range_m: f64,
    /// Radius of the virtual obstacle, metres.
    pub virtual_obstacle_radius_m: f64,
    /// Index of the detector whose first alarm latches the monitor.
    pub primary: usize,
    /// The fix stream's nominal period, µs (the scenario's dt). Δq is taken per
    /// nominal period: (q_t − q_{t−1})·nominal/(t − t_{−1}), so a lost fix or two
    /// does not read as a jump of q. 0 = no rescaling.
    pub nominal_dt_us: u64,
    /// A longer gap between two fixes is not evidence: the next tick computes no
    /// Δq and no innovation (both detectors skip it and re-warm from the next one),
    /// µs.
    pub gap_us: u64,
    /// The `ins` check's settings (its aided filter's GNSS R from the model's table).
    pub ins: crate::monitor::ins::InsConfig,
    /// The `ins` check's navigation filter settings.
    pub nav: crate::nav::NavConfig,
    /// How far before the detectors' change point the `extnav` rollback goes, µs.
    /// Default [`DEFAULT_ROLLBACK_MARGIN_US`].
    pub rollback_margin_us: u64,
    /// `ins`'s change point from the hinge fitted to its shadow's residual
    /// ([`crate::monitor::ins::InsCheck::onset_estimate_us`]) rather than from its BOCPD
    /// run length. Default true.
    pub ins_onset_fit: bool,
    /// The `extnav` step's bound on the companion filter's horizontal 1σ
    /// √(P_ee + P_nn), m: past it the response escalates to its next `mode:` step.
    /// Default [`DEFAULT_EXTNAV_SIGMA_FACTOR`] × the scenario's success radius.
    pub extnav_max_pos_sigma_m: f64,
}

/// Default [`TickConfig::gap_us`]: five nominal 5 Hz periods.
pub const DEFAULT_GAP_US: u64 = 1_000_000;

/// Default [`TickConfig::rollback_margin_us`]: 0.4 s (2 ticks at 5 Hz). Why: the
/// change point t_alarm − l̂·T is exact to a tick or two for a drag the latching
/// detector sees at once (the paper's drift: `bocpd_dq` fires 3–4 ticks after the
/// onset with l̂ = 3–4, change point − onset = 0.0 s median), and every second
/// rolled back further is a second more of unaided flight: on 100 CALIBRATION
/// seeds of the drift (`eval::episode::measure::extnav_design`) the goal rate is
/// 73 % with a margin of 0 or 0.4 s, 61 % with 1 s, 57 % with 2 s, 22 % of 60 with
/// 6 s (the unaided error grows ≈ ½·0.02 m/s²·t², `docs/fallback.md`). Two ticks
/// cover a run length one or two short at no measured cost. A detector that sees
/// a drag late (`ins` on slow drags: its change point is 10–50 s after the onset)
/// is not helped by any margin the mission can afford.
pub const DEFAULT_ROLLBACK_MARGIN_US: u64 = 400_000;

/// Default [`TickConfig::extnav_max_pos_sigma_m`] = this × the success radius
/// (paper scenario: 2 × 5 m = 10 m). Why: at a horizontal 1σ of 2R the chance that
/// the true position is within R of the estimate is 1 − exp(−R²/(2·(2R)²/2)) =
/// 1 − e^(−1/4) ≈ 22 %, so flying on to the goal is mostly a miss, and 2R is the
/// obstacle's 10 m protection radius: the avoidance no longer protects at 1σ.
/// Unaided the filter's σ_h grows roughly as ½·σ_b·t² (measured on the drift's test
/// seeds: median 7.9 m 30 s after the rollback, 12.3 m at 40 s, `docs/fallback.md`),
/// past the ≈ 25 s a drift mission still flies after the latch, so the bound cuts
/// few missions the estimate could still finish: on 100 calibration seeds 73 % reach
/// the goal with it and 75 % with no bound.
pub const DEFAULT_EXTNAV_SIGMA_FACTOR: f64 = 2.0;

impl TickConfig {
    /// The scenario's goal, cruise speed and speed limit; the model's
    /// scaling; the scenario's obstacle radius for the virtual obstacle;
    /// detector 0 primary.
    pub fn from_scenario(scenario: &Scenario, state_scale: StateScale, mode: Mode) -> Self {
        Self {
            mode,
            goal_enu_m: scenario.goal_enu_m,
            cruise_speed_m_s: scenario.cruise_speed_m_s,
            speed_limit_m_s: scenario.limits.speed_m_s,
            state_scale,
            virtual_obstacle_range_m: 100.0,
            virtual_obstacle_radius_m: scenario.obstacle.radius_m,
            primary: 0,
            nominal_dt_us: (scenario.dt_s * 1e6).round().max(1.0) as u64,
            gap_us: DEFAULT_GAP_US,
            ins: crate::monitor::ins::InsConfig::default(),
            nav: crate::nav::NavConfig::default(),
            rollback_margin_us: DEFAULT_ROLLBACK_MARGIN_US,
            ins_onset_fit: true,
            extnav_max_pos_sigma_m: DEFAULT_EXTNAV_SIGMA_FACTOR * scenario.success_radius_m,
        }
    }

    pub(super) fn validate(&self) -> Result<(), TickError> {
        let pos = |name, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(TickError::InvalidConfig {
                    name,
                    value: v,
                    requirement: "must be finite and > 0",
                })
            }
        };
        pos("cruise_speed_m_s", self.cruise_speed_m_s)?;
        pos("speed_limit_m_s", self.speed_limit_m_s)?;
        pos("virtual_obstacle_range_m", self.virtual_obstacle_range_m)?;
        pos("virtual_obstacle_radius_m", self.virtual_obstacle_radius_m)?;
        pos("extnav_max_pos_sigma_m", self.extnav_max_pos_sigma_m)?;
        for (i, v) in self.goal_enu_m.iter().enumerate() {
            if !v.is_finite() {
                return Err(TickError::InvalidConfig {
                    name: ["goal_e_m", "goal_n_m", "goal_u_m"][i],
                    value: *v,
                    requirement: "must be finite",
                });
            }
        }
        Ok(())
    }
}
