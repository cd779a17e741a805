//! The tick's output: the [`Decision`] (status, navigation, Φ, action, q, every
//! detector's verdict, the latch and the response actions) and its JSON line.
//!
//! [`Decision::write_json`] prints one JSON line with a fixed field order; floats are
//! printed by `serde_json` (ryu: the shortest string that round-trips), so the same
//! inputs give the same bytes.

use serde::ser::{SerializeMap, SerializeSeq};

use super::detectors::Signal;
use super::inputs::NavSource;
use super::response::{ResponseAction, ResponseState};
use crate::agent::{ACTION_DIM, STATE_DIM};
use crate::detect::{Diagnostics, SkipReason, Verdict};

/// Why a tick was skipped, or `Ok`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickStatus {
    /// Processed.
    Ok,
    /// GPS_RAW_INT had no 3-D fix.
    NoFix,
    /// The fix position was not finite.
    NonFiniteFix,
    /// Navigating on the estimator, but there is no (finite) estimator output.
    NoEstimator,
    /// Φ was not finite (e.g. a broken obstacle track).
    NonFiniteState,
    /// The networks refused Φ or returned a non-finite value.
    NonFiniteQ,
    /// `now_us` is before the previous tick's.
    TimeBackwards,
}

impl TickStatus {
    /// Stable snake-case name.
    pub fn name(self) -> &'static str {
        match self {
            TickStatus::Ok => "ok",
            TickStatus::NoFix => "no_fix",
            TickStatus::NonFiniteFix => "non_finite_fix",
            TickStatus::NoEstimator => "no_estimator",
            TickStatus::NonFiniteState => "non_finite_state",
            TickStatus::NonFiniteQ => "non_finite_q",
            TickStatus::TimeBackwards => "time_backwards",
        }
    }
}

/// One detector's part of a decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorReport {
    /// The slot's label.
    pub label: &'static str,
    /// Its signal.
    pub signal: Signal,
    /// This tick's verdict (alarm, skipped, diagnostics).
    pub verdict: Verdict,
    /// Latched since its first alarm.
    pub latched: bool,
    /// This tick is its first alarm.
    pub first_alarm: bool,
    /// Time of its first alarm, µs.
    pub first_alarm_us: Option<u64>,
}

/// The companion's navigation estimate handed to the autopilot (the
/// ExternalNav route): local ENU about home, at the tick's time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExtNavEstimate {
    /// Time of the estimate, µs (the monitor's clock, as the tick's `t_us`).
    pub t_us: u64,
    /// Position, ENU metres about home.
    pub pos_enu_m: [f64; 3],
    /// Velocity, ENU m/s.
    pub vel_enu_m_s: [f64; 3],
    /// 1-σ position uncertainty per ENU axis, metres (the filter's own).
    pub pos_sigma_m: [f64; 3],
    /// 1-σ velocity uncertainty per ENU axis, m/s.
    pub vel_sigma_m_s: [f64; 3],
}

/// The companion filter's rollback on the latched alarm, logged once in
/// the decision line of the tick (or command outcome) that did it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RollbackRecord {
    /// The alarm time the change point was estimated from, µs.
    pub alarm_us: u64,
    /// The earliest change point over the latched BOCPD-type detectors
    /// (alarm − MAP run length × nominal tick), µs; the alarm time when none
    /// carries a run length.
    pub change_point_us: u64,
    /// The detector whose estimate was the earliest (`none` without one).
    pub detector: &'static str,
    /// Its MAP run length, ticks.
    pub map_run_length: u64,
    /// The margin taken before the change point, µs.
    pub margin_us: u64,
    /// The time asked of the filter (change point − margin), µs.
    pub requested_us: u64,
    /// The time of the state restored, µs.
    pub reached_us: u64,
    /// The request was older than the buffer: rolled back as far as it reaches.
    pub limited: bool,
    /// GNSS updates dropped (applied after the restored state).
    pub dropped_gnss: usize,
    /// IMU samples re-propagated.
    pub replayed_imu: usize,
}

impl serde::Serialize for RollbackRecord {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("alarm_us", &self.alarm_us)?;
        m.serialize_entry("change_point_us", &self.change_point_us)?;
        m.serialize_entry("detector", self.detector)?;
        m.serialize_entry("map_run_length", &self.map_run_length)?;
        m.serialize_entry("margin_us", &self.margin_us)?;
        m.serialize_entry("requested_us", &self.requested_us)?;
        m.serialize_entry("reached_us", &self.reached_us)?;
        m.serialize_entry("limited", &self.limited)?;
        m.serialize_entry("dropped_gnss", &self.dropped_gnss)?;
        m.serialize_entry("replayed_imu", &self.replayed_imu)?;
        m.end()
    }
}

/// Everything one tick decided (the decision log's line).
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// The tick's time, µs.
    pub t_us: u64,
    /// Ticks since the monitor was built (skipped ones included).
    pub tick: u64,
    /// Ok or why skipped.
    pub status: TickStatus,
    /// The position navigated on.
    pub nav: NavSource,
    /// The ADS-B track was missing and the virtual obstacle stood in.
    pub virtual_obstacle: bool,
    /// Φ_t (scaled), when computed.
    pub phi: Option<[f32; STATE_DIM]>,
    /// a_t = μ(Φ_t) in tanh units.
    pub action: Option<[f32; ACTION_DIM]>,
    /// The flow-field velocity for a_t, ENU m/s (proposed in watch mode).
    pub velocity_enu_m_s: Option<[f64; 3]>,
    /// The setpoint to send, ENU m/s (fly mode, until the autopilot takes over).
    pub setpoint_enu_m_s: Option<[f64; 3]>,
    /// q_t = Q(Φ_t, a_t).
    pub q: Option<f64>,
    /// The position innovation, metres, when the previous tick gives context.
    pub innovation_m: Option<f64>,
    /// The `ins` statistic s_t (None while the check is unavailable). Not in the
    /// JSON line: the `ins` detector's report carries its verdict.
    pub ins_statistic: Option<f64>,
    /// The companion's estimate for the autopilot while an `extnav` response step
    /// runs: the daemon streams it as ODOMETRY. None otherwise. Not in the
    /// JSON line (the rollback and the response state are logged as events).
    pub extnav: Option<ExtNavEstimate>,
    /// The rollback done in this call; in the JSON line (after
    /// `actions`) only when present, so lines without one are unchanged.
    pub rollback: Option<RollbackRecord>,
    /// Per detector, in configuration order.
    pub detectors: Vec<DetectorReport>,
    /// The monitor's latched alarm.
    pub alarm: bool,
    /// This tick latched it.
    pub first_alarm: bool,
    /// The response machine's state after this tick.
    pub response: ResponseState,
    /// What the shell must do now.
    pub actions: Vec<ResponseAction>,
}

impl Decision {
    pub(super) fn empty() -> Self {
        Self {
            t_us: 0,
            tick: 0,
            status: TickStatus::Ok,
            nav: NavSource::Gnss,
            virtual_obstacle: false,
            phi: None,
            action: None,
            velocity_enu_m_s: None,
            setpoint_enu_m_s: None,
            q: None,
            innovation_m: None,
            extnav: None,
            rollback: None,
            ins_statistic: None,
            detectors: Vec::new(),
            alarm: false,
            first_alarm: false,
            response: ResponseState::Idle,
            actions: Vec::new(),
        }
    }

    /// The report of the detector labelled `label`.
    pub fn detector(&self, label: &str) -> Option<&DetectorReport> {
        self.detectors.iter().find(|d| d.label == label)
    }

    /// Append this decision as one JSON line (fixed field order) to `out`.
    ///
    /// # Errors
    /// Only if serialisation fails (it does not for these types).
    pub fn write_json(&self, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
        serde_json::to_writer(&mut *out, self)?;
        out.push(b'\n');
        Ok(())
    }
}

impl serde::Serialize for Decision {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("t_us", &self.t_us)?;
        m.serialize_entry("tick", &self.tick)?;
        m.serialize_entry("status", self.status.name())?;
        m.serialize_entry("nav", self.nav.name())?;
        m.serialize_entry("virtual_obstacle", &self.virtual_obstacle)?;
        m.serialize_entry("phi", &self.phi)?;
        m.serialize_entry("action", &self.action)?;
        m.serialize_entry("velocity_enu_m_s", &self.velocity_enu_m_s)?;
        m.serialize_entry("setpoint_enu_m_s", &self.setpoint_enu_m_s)?;
        m.serialize_entry("q", &self.q)?;
        m.serialize_entry("innovation_m", &self.innovation_m)?;
        m.serialize_entry("detectors", &Reports(&self.detectors))?;
        m.serialize_entry("alarm", &self.alarm)?;
        m.serialize_entry("first_alarm", &self.first_alarm)?;
        m.serialize_entry("response", self.response.name())?;
        m.serialize_entry("actions", &Actions(&self.actions))?;
        if let Some(r) = &self.rollback {
            m.serialize_entry("rollback", r)?;
        }
        m.end()
    }
}

struct Reports<'a>(&'a [DetectorReport]);
impl serde::Serialize for Reports<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(self.0.len()))?;
        for r in self.0 {
            seq.serialize_element(&Report(r))?;
        }
        seq.end()
    }
}

struct Report<'a>(&'a DetectorReport);
impl serde::Serialize for Report<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let r = self.0;
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("name", r.label)?;
        m.serialize_entry("signal", r.signal.name())?;
        m.serialize_entry("alarm", &r.verdict.alarm)?;
        m.serialize_entry("latched", &r.latched)?;
        m.serialize_entry("first_alarm_us", &r.first_alarm_us)?;
        m.serialize_entry(
            "skipped",
            &r.verdict.skipped.map(|k| match k {
                SkipReason::NonFinite => "non_finite",
                SkipReason::MissingDiagnostics => "missing_diagnostics",
            }),
        )?;
        match r.verdict.diagnostics {
            Diagnostics::Bocpd {
                map_run_length,
                map_prob,
                support,
                steps,
            } => {
                m.serialize_entry("map_run_length", &map_run_length)?;
                m.serialize_entry("map_prob", &map_prob)?;
                m.serialize_entry("support", &support)?;
                m.serialize_entry("steps", &steps)?;
            }
            Diagnostics::PageHinkley {
                test_increase,
                test_decrease,
                mean,
            } => {
                m.serialize_entry("test_increase", &test_increase)?;
                m.serialize_entry("test_decrease", &test_decrease)?;
                m.serialize_entry("mean", &mean)?;
            }
            Diagnostics::Threshold {
                chi2,
                chi2_limit,
                innovation_m,
                innovation_limit_m,
                chi2_alarm,
                innovation_alarm,
            } => {
                m.serialize_entry("chi2", &chi2)?;
                m.serialize_entry("chi2_limit", &chi2_limit)?;
                m.serialize_entry("innovation_m", &innovation_m)?;
                m.serialize_entry("innovation_limit_m", &innovation_limit_m)?;
                m.serialize_entry("chi2_alarm", &chi2_alarm)?;
                m.serialize_entry("innovation_alarm", &innovation_alarm)?;
            }
            Diagnostics::LstmAe { error, threshold } => {
                m.serialize_entry("error", &error)?;
                m.serialize_entry("threshold", &threshold)?;
            }
            Diagnostics::None => {}
        }
        m.end()
    }
}

struct Actions<'a>(&'a [ResponseAction]);
impl serde::Serialize for Actions<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(self.0.len()))?;
        for a in self.0 {
            seq.serialize_element(a)?;
        }
        seq.end()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_line_with_the_fixed_field_order() {
        let mut d = Decision::empty();
        d.t_us = 7;
        d.q = Some(-1.5);
        let mut out = Vec::new();
        assert!(d.write_json(&mut out).is_ok());
        let line = String::from_utf8_lossy(&out);
        assert_eq!(line.matches('\n').count(), 1);
        assert!(line.ends_with('\n'));
        let fields = [
            "\"t_us\":7",
            "\"tick\"",
            "\"status\":\"ok\"",
            "\"nav\":\"gnss\"",
            "\"virtual_obstacle\"",
            "\"phi\":null",
            "\"action\"",
            "\"velocity_enu_m_s\"",
            "\"setpoint_enu_m_s\"",
            "\"q\":-1.5",
            "\"innovation_m\"",
            "\"detectors\":[]",
            "\"alarm\":false",
            "\"first_alarm\"",
            "\"response\":\"idle\"",
            "\"actions\":[]",
        ];
        let mut at = 0;
        for f in fields {
            let i = line[at..].find(f).map(|i| i + at);
            assert!(i.is_some(), "{f} after byte {at} in {line}");
            at = i.unwrap_or(at);
        }
    }
}
