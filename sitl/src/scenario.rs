//! Scenario files: TOML → validated [`Scenario`].
//!
//! A scenario fixes everything about an episode except the seed and the
//! attack choice: the arena, home (the [`LocalFrame`] origin), start (with
//! random jitter), goal, success radius, cruise speed, the kinematic limits
//! (eq 8), the obstacle's crossing, the GNSS sky, noise and clock (eq 1), every
//! attack's parameters (eq 13–14), the inertial error model and the optional
//! `[sensors]` table (IMU rate, attitude and barometer errors), plus dt and
//! the step limit. Every table is `deny_unknown_fields`; the raw file is checked
//! into a [`Scenario`] whose errors are one line naming the field
//! (`obstacle.radius_m: must be > 0, got -3`). The default is the embedded
//! `fixtures/scenarios/paper.toml` ([`Scenario::paper`]).

use crate::geo::{Geodetic, LocalFrame};
use crate::gnss::{AttackParams, ClockConfig, Constellation, ConstellationConfig, GnssError};
use crate::inertial::InertialConfig;
use crate::obstacle::ObstacleConfig;
use crate::sensors::{MAX_IMU_RATE_HZ, SensorsConfig};
use crate::vehicle::VehicleLimits;
use nalgebra::Vector3;
use serde::Deserialize;
use std::path::Path;

/// The embedded default scenario (`fixtures/scenarios/paper.toml`).
pub const PAPER_TOML: &str = include_str!("../../fixtures/scenarios/paper.toml");

/// Why a scenario was refused. Display is one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    #[error("{source_name}: cannot read: {reason}")]
    Io { source_name: String, reason: String },
    #[error("{source_name}: line {line}: {message}")]
    Parse {
        source_name: String,
        line: usize,
        message: String,
    },
    #[error("{source_name}: {field}: {reason}")]
    Invalid {
        source_name: String,
        field: String,
        reason: String,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    dt_s: f64,
    max_steps: u32,
    cruise_speed_m_s: f64,
    success_radius_m: f64,
    arena: RawArena,
    home: RawHome,
    start: RawStart,
    goal: RawGoal,
    limits: VehicleLimits,
    obstacle: ObstacleConfig,
    gnss: RawGnss,
    attack: AttackParams,
    inertial: InertialConfig,
    /// Optional: absent means every default ([`SensorsConfig::default`]).
    #[serde(default)]
    sensors: SensorsConfig,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawArena {
    min_enu_m: [f64; 3],
    max_enu_m: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHome {
    lat_deg: f64,
    lon_deg: f64,
    alt_m: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStart {
    enu_m: [f64; 3],
    jitter_m: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGoal {
    enu_m: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGnss {
    code_sigma_m: f64,
    #[serde(default = "default_doppler_sigma_m_s")]
    doppler_sigma_m_s: f64,
    constellation: ConstellationConfig,
    clock: ClockConfig,
}

/// The box the vehicle must stay in, ENU metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arena {
    pub min_enu_m: Vector3<f64>,
    pub max_enu_m: Vector3<f64>,
}

impl Arena {
    /// Is `p` inside (boundary included)?
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.min_enu_m[i] && p[i] <= self.max_enu_m[i])
    }
}

/// The default range-rate (Doppler) noise, m/s: twice what a consumer
/// receiver's datasheet implies (u-blox NEO-M8: velocity accuracy 0.05 m/s,
/// 50 % at 30 m/s, i.e. ≈ 0.04 m/s 1σ per axis at HDOP ≈ 1), to leave room
/// for the dynamics and multipath of a small airframe.
pub const DEFAULT_DOPPLER_SIGMA_M_S: f64 = 0.1;

fn default_doppler_sigma_m_s() -> f64 {
    DEFAULT_DOPPLER_SIGMA_M_S
}

/// GNSS settings: sky, code noise, clock.
#[derive(Debug, Clone, PartialEq)]
pub struct GnssSettings {
    /// Code noise σ per pseudorange, metres.
    pub code_sigma_m: f64,
    /// Range-rate (Doppler) noise σ per satellite, m/s; the receiver solves a
    /// velocity from them ([`crate::gnss::solve_velocity`]). 0 = the receiver
    /// reports no velocity (GPS_RAW_INT `vel`/`cog` unknown), as before.
    /// Default [`DEFAULT_DOPPLER_SIGMA_M_S`].
    pub doppler_sigma_m_s: f64,
    pub constellation: ConstellationConfig,
    pub clock: ClockConfig,
}

/// A validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Where it came from (file name or `paper.toml (embedded)`), for messages.
    pub source_name: String,
    /// Agent tick, seconds.
    pub dt_s: f64,
    /// Episode limit, steps.
    pub max_steps: u32,
    /// Cruise speed C of the flow field, m/s.
    pub cruise_speed_m_s: f64,
    /// Goal reached when the true position is within this, metres.
    pub success_radius_m: f64,
    pub arena: Arena,
    /// Home: origin of the local ENU frame.
    pub home: Geodetic,
    /// Nominal start, ENU metres.
    pub start_enu_m: Vector3<f64>,
    /// Uniform ± jitter of the start per axis, metres.
    pub start_jitter_m: Vector3<f64>,
    /// Goal, ENU metres.
    pub goal_enu_m: Vector3<f64>,
    pub limits: VehicleLimits,
    pub obstacle: ObstacleConfig,
    pub gnss: GnssSettings,
    pub attack: AttackParams,
    pub inertial: InertialConfig,
    /// IMU, attitude and barometer (`[sensors]`, optional; see
    /// [`crate::sensors`]). `imu_rate_hz` is checked to give a whole number
    /// of samples per tick.
    pub sensors: SensorsConfig,
}

impl Scenario {
    /// The embedded default (`fixtures/scenarios/paper.toml`).
    ///
    /// # Errors
    /// Only if the embedded file is broken (a test guards it).
    pub fn paper() -> Result<Self, ScenarioError> {
        Self::from_toml_str(PAPER_TOML, "paper.toml (embedded)")
    }

    /// Same as [`Scenario::paper`].
    ///
    /// # Errors
    /// As [`Scenario::paper`].
    pub fn default_embedded() -> Result<Self, ScenarioError> {
        Self::paper()
    }

    /// Read and validate a scenario file.
    ///
    /// # Errors
    /// The file cannot be read, is not valid TOML for the schema, or fails a
    /// check; the message names the file and the field.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::Io {
            source_name: name.clone(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text, &name)
    }

    /// Parse and validate TOML text; `source_name` labels the messages.
    ///
    /// # Errors
    /// Unknown or missing keys, wrong types, or a failed check (one line).
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, ScenarioError> {
        let raw: RawScenario = toml::from_str(text).map_err(|e| {
            let start = e.span().map(|s| s.start.min(text.len())).unwrap_or(0);
            let before = &text[..start];
            let line = before.matches('\n').count() + 1;
            // Name the table the error sits in (the last header above it).
            let line_start = before.rfind('\n').map_or(0, |i| i + 1);
            let on_header = text[line_start..].trim_start().starts_with('[');
            let table = before[..line_start]
                .lines()
                .rev()
                .map(str::trim)
                .find(|l| l.starts_with('[') && l.ends_with(']'))
                .filter(|_| !on_header)
                .map(|h| format!("{h} "))
                .unwrap_or_default();
            ScenarioError::Parse {
                source_name: source_name.to_string(),
                line,
                message: format!("{table}{}", e.message().replace('\n', " ").trim()),
            }
        })?;
        validate(raw, source_name)
    }

    /// The local ENU frame about home.
    pub fn frame(&self) -> LocalFrame {
        LocalFrame::new(self.home)
    }
}

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

struct Check<'a> {
    source_name: &'a str,
}

impl Check<'_> {
    fn fail(&self, field: &str, reason: String) -> ScenarioError {
        ScenarioError::Invalid {
            source_name: self.source_name.to_string(),
            field: field.to_string(),
            reason,
        }
    }
    fn finite(&self, field: &str, x: f64) -> Result<(), ScenarioError> {
        if x.is_finite() {
            Ok(())
        } else {
            Err(self.fail(field, format!("must be a finite number, got {x}")))
        }
    }
    fn positive(&self, field: &str, x: f64) -> Result<(), ScenarioError> {
        self.finite(field, x)?;
        if x > 0.0 {
            Ok(())
        } else {
            Err(self.fail(field, format!("must be > 0, got {x}")))
        }
    }
    fn non_negative(&self, field: &str, x: f64) -> Result<(), ScenarioError> {
        self.finite(field, x)?;
        if x >= 0.0 {
            Ok(())
        } else {
            Err(self.fail(field, format!("must be >= 0, got {x}")))
        }
    }
    fn within(&self, field: &str, x: f64, lo: f64, hi: f64) -> Result<(), ScenarioError> {
        self.finite(field, x)?;
        if (lo..=hi).contains(&x) {
            Ok(())
        } else {
            Err(self.fail(field, format!("must be in [{lo}, {hi}], got {x}")))
        }
    }
    fn finite3(&self, field: &str, a: [f64; 3]) -> Result<(), ScenarioError> {
        if a.iter().all(|x| x.is_finite()) {
            Ok(())
        } else {
            Err(self.fail(field, format!("must be finite numbers, got {a:?}")))
        }
    }
}

fn gnss_field(c: &Check<'_>, prefix: &str, e: GnssError) -> ScenarioError {
    let GnssError::Config { field, reason } = e;
    c.fail(&format!("{prefix}{field}"), reason)
}

fn validate(raw: RawScenario, source_name: &str) -> Result<Scenario, ScenarioError> {
    let c = Check { source_name };
    c.positive("dt_s", raw.dt_s)?;
    if raw.max_steps == 0 {
        return Err(c.fail("max_steps", "must be >= 1, got 0".to_string()));
    }
    c.positive("cruise_speed_m_s", raw.cruise_speed_m_s)?;
    c.positive("success_radius_m", raw.success_radius_m)?;

    c.finite3("arena.min_enu_m", raw.arena.min_enu_m)?;
    c.finite3("arena.max_enu_m", raw.arena.max_enu_m)?;
    for i in 0..3 {
        if raw.arena.min_enu_m[i] >= raw.arena.max_enu_m[i] {
            return Err(c.fail(
                "arena.max_enu_m",
                format!(
                    "must exceed arena.min_enu_m on every axis, got {:?} vs {:?}",
                    raw.arena.max_enu_m, raw.arena.min_enu_m
                ),
            ));
        }
    }
    let arena = Arena {
        min_enu_m: v3(raw.arena.min_enu_m),
        max_enu_m: v3(raw.arena.max_enu_m),
    };

    c.within("home.lat_deg", raw.home.lat_deg, -90.0, 90.0)?;
    c.within("home.lon_deg", raw.home.lon_deg, -180.0, 180.0)?;
    c.within("home.alt_m", raw.home.alt_m, -500.0, 20_000.0)?;

    c.finite3("start.enu_m", raw.start.enu_m)?;
    c.finite3("start.jitter_m", raw.start.jitter_m)?;
    if raw.start.jitter_m.iter().any(|&j| j < 0.0) {
        return Err(c.fail(
            "start.jitter_m",
            format!("must be >= 0 on every axis, got {:?}", raw.start.jitter_m),
        ));
    }
    let start = v3(raw.start.enu_m);
    let jitter = v3(raw.start.jitter_m);
    let corner_lo = start - jitter;
    let corner_hi = start + jitter;
    if !arena.contains(&corner_lo) || !arena.contains(&corner_hi) {
        return Err(c.fail(
            "start.enu_m",
            format!(
                "start ± jitter must lie inside the arena, got {:?} ± {:?}",
                raw.start.enu_m, raw.start.jitter_m
            ),
        ));
    }
    c.finite3("goal.enu_m", raw.goal.enu_m)?;
    let goal = v3(raw.goal.enu_m);
    if !arena.contains(&goal) {
        return Err(c.fail(
            "goal.enu_m",
            format!("must lie inside the arena, got {:?}", raw.goal.enu_m),
        ));
    }
    let path_m = (goal - start).norm();
    if path_m <= raw.success_radius_m + jitter.norm() {
        return Err(c.fail(
            "goal.enu_m",
            format!("goal is within the success radius of the start ({path_m:.1} m)"),
        ));
    }

    let l = &raw.limits;
    c.positive("limits.speed_m_s", l.speed_m_s)?;
    c.positive("limits.climb_rate_m_s", l.climb_rate_m_s)?;
    c.positive("limits.yaw_rate_deg_s", l.yaw_rate_deg_s)?;
    c.finite("limits.flight_path_angle_deg", l.flight_path_angle_deg)?;
    if !(l.flight_path_angle_deg > 0.0 && l.flight_path_angle_deg <= 90.0) {
        return Err(c.fail(
            "limits.flight_path_angle_deg",
            format!("must be in (0, 90], got {}", l.flight_path_angle_deg),
        ));
    }
    if raw.cruise_speed_m_s > l.speed_m_s {
        return Err(c.fail(
            "cruise_speed_m_s",
            format!(
                "must not exceed limits.speed_m_s ({}), got {}",
                l.speed_m_s, raw.cruise_speed_m_s
            ),
        ));
    }

    let o = &raw.obstacle;
    c.positive("obstacle.radius_m", o.radius_m)?;
    c.non_negative("obstacle.speed_m_s", o.speed_m_s)?;
    c.finite("obstacle.conflict_fraction", o.conflict_fraction)?;
    if !(o.conflict_fraction > 0.0 && o.conflict_fraction < 1.0) {
        return Err(c.fail(
            "obstacle.conflict_fraction",
            format!("must be in (0, 1), got {}", o.conflict_fraction),
        ));
    }
    c.finite("obstacle.crossing_angle_deg", o.crossing_angle_deg)?;
    c.non_negative("obstacle.timing_jitter_s", o.timing_jitter_s)?;
    c.non_negative("obstacle.offset_jitter_m", o.offset_jitter_m)?;
    if o.icao_address > 0x00FF_FFFF {
        return Err(c.fail(
            "obstacle.icao_address",
            format!("must fit in 24 bits, got {:#x}", o.icao_address),
        ));
    }
    // At the encounter the obstacle sits on the conflict point (± offset):
    // the goal and the start must be outside it then.
    let slack_m = o.offset_jitter_m + jitter.norm();
    let goal_gap_m = (1.0 - o.conflict_fraction) * path_m;
    if goal_gap_m <= o.radius_m + slack_m {
        return Err(c.fail(
            "obstacle.radius_m",
            format!(
                "goal lies inside the obstacle at the encounter: goal is {goal_gap_m:.1} m from the conflict point, radius {} m (+{slack_m:.1} m jitter)",
                o.radius_m
            ),
        ));
    }
    let start_gap_m = o.conflict_fraction * path_m;
    if start_gap_m <= o.radius_m + slack_m {
        return Err(c.fail(
            "obstacle.radius_m",
            format!(
                "start lies inside the obstacle at the encounter: start is {start_gap_m:.1} m from the conflict point, radius {} m (+{slack_m:.1} m jitter)",
                o.radius_m
            ),
        ));
    }

    let g = &raw.gnss;
    c.positive("gnss.code_sigma_m", g.code_sigma_m)?;
    if !(g.doppler_sigma_m_s.is_finite() && (0.0..=10.0).contains(&g.doppler_sigma_m_s)) {
        return Err(c.fail(
            "gnss.doppler_sigma_m_s",
            format!("must lie in [0, 10] m/s, got {}", g.doppler_sigma_m_s),
        ));
    }
    g.clock.validate().map_err(|e| gnss_field(&c, "gnss.", e))?;
    // Build the sky once so a bad constellation is refused here, not at the
    // first episode (the draw from this throwaway RNG is not used).
    let frame = LocalFrame::new(Geodetic::from_deg(
        raw.home.lat_deg,
        raw.home.lon_deg,
        raw.home.alt_m,
    ));
    Constellation::new(&g.constellation, &frame, &mut crate::rng::seeded(0)).map_err(|e| {
        // The gnss code names its fields `gnss.x`; here they sit in [gnss.constellation].
        let GnssError::Config { field, reason } = e;
        let field = field.strip_prefix("gnss.").unwrap_or(field);
        c.fail(&format!("gnss.constellation.{field}"), reason)
    })?;

    raw.attack
        .validate()
        .map_err(|e| c.fail(e.field, e.reason))?;

    let i = &raw.inertial;
    c.non_negative("inertial.accel_bias_sigma_m_s2", i.accel_bias_sigma_m_s2)?;
    c.non_negative(
        "inertial.velocity_random_walk_m_s_sqrt_s",
        i.velocity_random_walk_m_s_sqrt_s,
    )?;
    c.within(
        "inertial.gnss_position_gain",
        i.gnss_position_gain,
        0.0,
        1.0,
    )?;
    c.within(
        "inertial.gnss_velocity_gain",
        i.gnss_velocity_gain,
        0.0,
        1.0,
    )?;

    let se = &raw.sensors;
    c.positive("sensors.imu_rate_hz", se.imu_rate_hz)?;
    if se.imu_rate_hz > MAX_IMU_RATE_HZ {
        return Err(c.fail(
            "sensors.imu_rate_hz",
            format!("must be <= {MAX_IMU_RATE_HZ} Hz, got {}", se.imu_rate_hz),
        ));
    }
    if se.samples_per_tick(raw.dt_s).is_none() {
        return Err(c.fail(
            "sensors.imu_rate_hz",
            format!(
                "must be an integer multiple of 1/dt_s = {} Hz (whole samples per tick), got {}",
                1.0 / raw.dt_s,
                se.imu_rate_hz
            ),
        ));
    }
    c.non_negative(
        "sensors.attitude_roll_pitch_sigma_deg",
        se.attitude_roll_pitch_sigma_deg,
    )?;
    c.non_negative("sensors.attitude_yaw_sigma_deg", se.attitude_yaw_sigma_deg)?;
    c.non_negative("sensors.baro_noise_sigma_hpa", se.baro_noise_sigma_hpa)?;
    c.non_negative(
        "sensors.baro_drift_sigma_pa_per_min",
        se.baro_drift_sigma_pa_per_min,
    )?;

    Ok(Scenario {
        source_name: source_name.to_string(),
        dt_s: raw.dt_s,
        max_steps: raw.max_steps,
        cruise_speed_m_s: raw.cruise_speed_m_s,
        success_radius_m: raw.success_radius_m,
        arena,
        home: Geodetic::from_deg(raw.home.lat_deg, raw.home.lon_deg, raw.home.alt_m),
        start_enu_m: start,
        start_jitter_m: jitter,
        goal_enu_m: goal,
        limits: raw.limits,
        obstacle: raw.obstacle,
        gnss: GnssSettings {
            code_sigma_m: raw.gnss.code_sigma_m,
            doppler_sigma_m_s: raw.gnss.doppler_sigma_m_s,
            constellation: raw.gnss.constellation,
            clock: raw.gnss.clock,
        },
        attack: raw.attack,
        inertial: raw.inertial,
        sensors: raw.sensors,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_paper_scenario_is_valid_and_matches_the_paper() {
        let s = Scenario::paper().unwrap();
        assert!((s.dt_s - 0.2).abs() < 1e-12);
        assert_eq!(s.max_steps, 500);
        assert_eq!(s.attack.onset_step, 100);
        assert_eq!(s.attack.duration_steps, 50);
        assert_eq!(s.attack.target_enu_m, [0.0, 0.0, 0.0]);
        assert!((s.gnss.code_sigma_m - 1.0).abs() < 1e-12);
    }

    fn with(from: &str, to: &str) -> Result<Scenario, ScenarioError> {
        assert!(PAPER_TOML.contains(from), "fixture lacks {from:?}");
        Scenario::from_toml_str(&PAPER_TOML.replacen(from, to, 1), "t.toml")
    }

    #[test]
    fn refusals_name_the_field_on_one_line() {
        let cases = [
            ("radius_m = 10.0", "radius_m = -3.0", "obstacle.radius_m"),
            ("dt_s = 0.2", "dt_s = 0.0", "dt_s"),
            ("dt_s = 0.2", "dt_s = -0.2", "dt_s"),
            ("radius_m = 10.0", "radius_m = 10.0\nradius = 4.0", "radius"),
            (
                "radius_m = 10.0",
                "radius_m = 150.0",
                "goal lies inside the obstacle",
            ),
            ("max_steps = 500", "max_steps = 0", "max_steps"),
        ];
        for (from, to, needle) in cases {
            let e = with(from, to).unwrap_err().to_string();
            assert!(e.contains(needle), "{to:?}: {e}");
            assert!(!e.contains('\n'), "{e}");
            assert!(e.starts_with("t.toml"), "{e}");
        }
    }

    #[test]
    fn sensors_table_is_optional_checked_and_closed() {
        let s = Scenario::paper().unwrap();
        assert_eq!(s.sensors.samples_per_tick(s.dt_s), Some(10));
        let tail = |t: &str| {
            let text = format!("{PAPER_TOML}\n[sensors]\n{t}\n");
            let text = if PAPER_TOML.contains("[sensors]") {
                // The fixture carries the table: replace it.
                let head = &PAPER_TOML[..PAPER_TOML.find("[sensors]").unwrap()];
                format!("{head}[sensors]\n{t}\n")
            } else {
                text
            };
            Scenario::from_toml_str(&text, "t.toml")
        };
        assert_eq!(
            tail("imu_rate_hz = 100.0").unwrap().sensors.imu_rate_hz,
            100.0
        );
        assert_eq!(
            tail("").unwrap().sensors,
            SensorsConfig::default(),
            "an empty table means every default"
        );
        for (bad, needle) in [
            (
                "imu_rate_hz = 12.0",
                "sensors.imu_rate_hz: must be an integer multiple of 1/dt_s = 5 Hz",
            ),
            ("imu_rate_hz = 2.0", "sensors.imu_rate_hz"),
            ("imu_rate_hz = 0.0", "sensors.imu_rate_hz: must be > 0"),
            ("imu_rate_hz = 5000.0", "sensors.imu_rate_hz: must be <="),
            (
                "baro_noise_sigma_hpa = -1.0",
                "sensors.baro_noise_sigma_hpa",
            ),
            ("imu_rate = 50.0", "unknown field `imu_rate`"),
        ] {
            let e = tail(bad).unwrap_err().to_string();
            assert!(e.contains(needle), "{bad:?}: {e}");
            assert!(!e.contains('\n'), "{e}");
            assert!(e.starts_with("t.toml"), "{e}");
        }
    }

    #[test]
    fn ramp_accel_is_optional_and_checked() {
        let key = "ramp_accel_m_s2 = 0.05";
        assert_eq!(Scenario::paper().unwrap().attack.ramp_accel_m_s2, 0.05);
        let s = with(key, "").unwrap();
        assert_eq!(s.attack.ramp_accel_m_s2, 0.05, "absent: the default");
        let s = with(key, "ramp_accel_m_s2 = 0.02").unwrap();
        assert_eq!(s.attack.ramp_accel_m_s2, 0.02);
        for bad in ["0.0", "-0.1", "nan", "inf"] {
            let e = with(key, &format!("ramp_accel_m_s2 = {bad}")).unwrap_err();
            assert!(
                matches!(&e, ScenarioError::Invalid { field, .. } if field == "attack.ramp_accel_m_s2"),
                "{bad}: {e}"
            );
            assert!(!e.to_string().contains('\n'), "{e}");
        }
    }

    #[test]
    fn unknown_key_reports_its_line() {
        let e = with("radius_m = 10.0", "radius_m = 10.0\nradius = 4.0")
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field `radius`"), "{e}");
        assert!(e.contains("line "), "{e}");
    }
}
