//! The response policy: what the monitor does once its alarm has latched,
//! as a pure state machine (README, "Response policy").
//!
//! A policy is a chain of steps, written comma-separated (`ekf-source`,
//! `mode:rtl`, `ekf-source,mode:land`, `alarm`):
//! - `alarm`: report only (a STATUSTEXT); the chain ends there.
//! - `extnav`: the companion's own filter rolls back to the change
//!   point, drops every GNSS update after it and goes on unaided; the same
//!   MAV_CMD_SET_EKF_SOURCE_SET 2 as `ekf-source` is sent (on a real autopilot
//!   source set 2 is configured as ExternalNav, ArduPilot EK3_SRC2_POSXY = 6,
//!   VELXY = 6, POSZ = 1 baro), the daemon streams the companion's estimate as
//!   ODOMETRY ([`super::Decision::extnav`]) and the tick navigates on it
//!   ([`super::NavSource::Companion`]). Skipped to the next step, with a
//!   STATUSTEXT, when the filter is not available at the alarm. When the
//!   filter's horizontal 1σ passes the configured bound
//!   ([`Response::escalate_on_uncertainty`]) the chain jumps to its next
//!   `mode:` step.
//! - `ekf-source`: MAV_CMD_SET_EKF_SOURCE_SET 2 (ArduPilot's non-GNSS source
//!   set) and, from the moment it is sent, the tick navigates on the
//!   estimator's position (GLOBAL_POSITION_INT) instead of the GNSS fix.
//! - `mode:NAME`: MAV_CMD_DO_SET_MODE to an ArduCopter mode
//!   ([`CopterMode`], e.g. `rtl`, `land`, `brake`); once accepted, the
//!   autopilot flies and the tick stops emitting setpoints.
//!
//! Escalation: a command step that ends in anything but ACCEPTED (denied,
//! failed, unsupported, timed out — the shell's
//! [`crate::link::vocab::Outcome`], fed back with
//! [`Response::on_outcome`]) starts the next step; when the chain runs out
//! the response is `exhausted` (reported, nothing more is tried). The
//! machine never sends a command twice: resends with a raised
//! `confirmation` are the shell's command protocol
//! ([`crate::link::command::CommandTracker`]).
//!
//! Invariants: [`Response::on_alarm`] acts once (later calls do nothing);
//! an outcome for a command the machine is not waiting for is ignored.

use crate::link::vocab::Outcome;
use crate::link::vocab::{Command, CopterMode, Severity};

/// The EKF source set ArduPilot is told to switch to (2 = the non-GNSS set).
pub const FALLBACK_SOURCE_SET: u8 = 2;

/// One step of a policy chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// Report only.
    Alarm,
    /// SET_EKF_SOURCE_SET 2 and navigate on the estimator.
    EkfSource,
    /// Roll the companion's filter back, SET_EKF_SOURCE_SET 2 (ExternalNav) and
    /// stream and navigate on the companion's unaided estimate.
    ExtNav,
    /// DO_SET_MODE to this mode.
    Mode(CopterMode),
}

impl Step {
    /// The policy syntax of this step (`alarm`, `ekf-source`, `mode:RTL`).
    pub fn spec(&self) -> String {
        match self {
            Step::Alarm => "alarm".to_string(),
            Step::EkfSource => "ekf-source".to_string(),
            Step::ExtNav => "extnav".to_string(),
            Step::Mode(m) => format!("mode:{}", m.name()),
        }
    }

    /// The MAVLink command this step sends, if any.
    pub fn command(&self) -> Option<Command> {
        match self {
            Step::Alarm => None,
            Step::EkfSource | Step::ExtNav => Some(Command::SetEkfSourceSet {
                set: FALLBACK_SOURCE_SET,
            }),
            Step::Mode(m) => Some(Command::SetMode(*m)),
        }
    }
}

/// A policy string that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PolicyError {
    /// The policy is empty (or has an empty element).
    #[error(
        "response policy: empty step in {policy:?} (expected alarm, extnav, ekf-source or mode:NAME)"
    )]
    EmptyStep {
        /// The whole policy string.
        policy: String,
    },
    /// A step is none of the known kinds.
    #[error(
        "response policy: unknown step {step:?} (expected alarm, extnav, ekf-source or mode:NAME)"
    )]
    UnknownStep {
        /// The offending element.
        step: String,
    },
    /// `mode:NAME` with a mode ArduCopter does not have here.
    #[error("response policy: unknown mode {name:?} in {step:?} (known: {known})")]
    UnknownMode {
        /// The element.
        step: String,
        /// The mode name as written.
        name: String,
        /// The known names, comma-separated.
        known: String,
    },
    /// `alarm` is not the last step (nothing after it would ever run).
    #[error("response policy: {policy:?}: alarm ends the chain, so it must be the last step")]
    AlarmNotLast {
        /// The whole policy string.
        policy: String,
    },
}

/// A parsed policy chain (at least one step).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Policy {
    steps: Vec<Step>,
}

impl Policy {
    /// Parse `alarm`, `extnav`, `ekf-source`, `mode:NAME` or a comma-separated chain
    /// of them (case-insensitive, spaces around elements ignored).
    ///
    /// # Errors
    /// [`PolicyError`] naming the element that does not parse.
    pub fn parse(text: &str) -> Result<Self, PolicyError> {
        let mut steps = Vec::new();
        for raw in text.split(',') {
            let s = raw.trim();
            if s.is_empty() {
                return Err(PolicyError::EmptyStep {
                    policy: text.to_string(),
                });
            }
            let lower = s.to_ascii_lowercase();
            let step = if lower == "alarm" {
                Step::Alarm
            } else if lower == "ekf-source" {
                Step::EkfSource
            } else if lower == "extnav" {
                Step::ExtNav
            } else if let Some(name) = lower.strip_prefix("mode:") {
                let name = name.trim();
                // PX4's spellings (HOLD, POSCTL, ALTCTL) name the same modes.
                let name = match crate::link::vocab::copter_mode_alias(name) {
                    Some(m) => m.name(),
                    None => name,
                };
                let mode = CopterMode::from_name(name).ok_or_else(|| PolicyError::UnknownMode {
                    step: s.to_string(),
                    name: name.to_string(),
                    known: CopterMode::ALL
                        .iter()
                        .map(|m| m.name())
                        .collect::<Vec<_>>()
                        .join(", "),
                })?;
                Step::Mode(mode)
            } else {
                return Err(PolicyError::UnknownStep {
                    step: s.to_string(),
                });
            };
            steps.push(step);
        }
        if steps[..steps.len() - 1].contains(&Step::Alarm) {
            return Err(PolicyError::AlarmNotLast {
                policy: text.to_string(),
            });
        }
        Ok(Self { steps })
    }

    /// Report only.
    pub fn alarm_only() -> Self {
        Self {
            steps: vec![Step::Alarm],
        }
    }

    /// The steps, in escalation order.
    pub fn steps(&self) -> &[Step] {
        &self.steps
    }

    /// The policy in its own syntax (`ekf-source,mode:RTL`).
    pub fn spec(&self) -> String {
        self.steps
            .iter()
            .map(Step::spec)
            .collect::<Vec<_>>()
            .join(",")
    }
}

impl std::str::FromStr for Policy {
    type Err = PolicyError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::parse(s)
    }
}

/// What the shell must do for the response.
#[derive(Debug, Clone, PartialEq)]
pub enum ResponseAction {
    /// Submit this command through the command protocol (and feed its
    /// outcome back with [`Response::on_outcome`]).
    Submit(Command),
    /// Send a STATUSTEXT (and log it).
    StatusText {
        /// MAVLink severity.
        severity: Severity,
        /// The text (≤ 50 bytes per chunk; the encoder chunks longer ones).
        text: String,
    },
    /// From now on the tick navigates on the estimator's position (the
    /// in-process shell also switches the world's source here).
    NavigateOnEstimator,
    /// From now on the tick navigates on the companion's own (rolled-back,
    /// unaided) estimate and the shell streams [`super::Decision::extnav`] to the
    /// autopilot; the monitor has rolled its filter back in this call (the
    /// rollback is in the same decision's `rollback` field).
    NavigateOnCompanion,
}

impl ResponseAction {
    /// A stable short name for the decision log.
    pub fn kind(&self) -> &'static str {
        match self {
            ResponseAction::Submit(_) => "submit",
            ResponseAction::StatusText { .. } => "statustext",
            ResponseAction::NavigateOnEstimator => "navigate_on_estimator",
            ResponseAction::NavigateOnCompanion => "navigate_on_companion",
        }
    }
}

fn severity_name(s: Severity) -> &'static str {
    match s {
        Severity::Emergency => "emergency",
        Severity::Alert => "alert",
        Severity::Critical => "critical",
        Severity::Error => "error",
        Severity::Warning => "warning",
        Severity::Notice => "notice",
        Severity::Info => "info",
        Severity::Debug => "debug",
    }
}

/// The command in the decision log's words (`set_ekf_source_set 2`, `do_set_mode RTL`).
pub fn command_label(c: &Command) -> String {
    match c {
        Command::SetEkfSourceSet { set } => format!("set_ekf_source_set {set}"),
        Command::SetMode(m) => format!("do_set_mode {}", m.name()),
        Command::SetPx4Mode(m) => format!("do_set_mode {}", m.name()),
        Command::SetMessageInterval {
            message_id,
            interval_us,
        } => format!("set_message_interval {message_id} {interval_us}"),
        Command::RequestMessage { message_id } => format!("request_message {message_id}"),
    }
}

impl serde::Serialize for ResponseAction {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("kind", self.kind())?;
        match self {
            ResponseAction::Submit(c) => m.serialize_entry("command", &command_label(c))?,
            ResponseAction::StatusText { severity, text } => {
                m.serialize_entry("severity", severity_name(*severity))?;
                m.serialize_entry("text", text)?;
            }
            ResponseAction::NavigateOnEstimator | ResponseAction::NavigateOnCompanion => {}
        }
        m.end()
    }
}

/// Where the response stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResponseState {
    /// No alarm yet.
    Idle,
    /// Step `index` sent its command and waits for the outcome.
    Waiting {
        /// Index into the policy's steps.
        index: usize,
    },
    /// Step `index` succeeded (accepted, or `alarm` reported).
    Done {
        /// Index into the policy's steps.
        index: usize,
    },
    /// Every step was tried and none was accepted.
    Exhausted,
}

impl ResponseState {
    /// Stable lower-case name.
    pub fn name(&self) -> &'static str {
        match self {
            ResponseState::Idle => "idle",
            ResponseState::Waiting { .. } => "waiting",
            ResponseState::Done { .. } => "done",
            ResponseState::Exhausted => "exhausted",
        }
    }
}

/// The response state machine for one flight.
#[derive(Debug, Clone, PartialEq)]
pub struct Response {
    policy: Policy,
    state: ResponseState,
    navigate_on_estimator: bool,
    autopilot_in_control: bool,
    /// Whether the companion's filter can back an `extnav` step (set by the
    /// monitor each tick; read when the step starts).
    extnav_available: bool,
    /// Why not, for the STATUSTEXT of a skipped step.
    extnav_unavailable_reason: &'static str,
    /// An `extnav` step has started: navigate on the companion's estimate.
    navigate_on_companion: bool,
    /// The uncertainty escalation has happened (it happens once).
    uncertainty_escalated: bool,
}

impl Response {
    /// A machine in [`ResponseState::Idle`].
    pub fn new(policy: Policy) -> Self {
        Self {
            policy,
            state: ResponseState::Idle,
            navigate_on_estimator: false,
            autopilot_in_control: false,
            extnav_available: false,
            extnav_unavailable_reason: "no companion filter",
            navigate_on_companion: false,
            uncertainty_escalated: false,
        }
    }

    /// Whether the companion's filter can back an `extnav` step, and if not why
    /// (the monitor sets this each tick; an `extnav` step that starts while it is
    /// false is skipped to the next step, said in a STATUSTEXT).
    pub fn set_extnav_available(&mut self, available: bool, reason: &'static str) {
        self.extnav_available = available;
        self.extnav_unavailable_reason = reason;
    }

    /// Has an `extnav` step started (navigate on the companion's estimate)?
    pub fn navigate_on_companion(&self) -> bool {
        self.navigate_on_companion
    }

    /// Has the uncertainty escalation happened?
    pub fn uncertainty_escalated(&self) -> bool {
        self.uncertainty_escalated
    }

    /// The companion's filter could not be rolled back after its `extnav` step
    /// started (no buffered state): the step counts as failed and the chain
    /// escalates, as for a denied command.
    pub fn extnav_failed(&mut self, why: &str, out: &mut Vec<ResponseAction>) {
        let ResponseState::Waiting { index } = self.state else {
            return;
        };
        if self.policy.steps.get(index) != Some(&Step::ExtNav) {
            return;
        }
        self.navigate_on_companion = false;
        out.push(ResponseAction::StatusText {
            severity: Severity::Error,
            text: format!("driftguard: extnav failed ({why})"),
        });
        self.start(index + 1, out);
    }

    /// The companion's horizontal 1σ, `sigma_h_m`, against `bound_m`, while an
    /// `extnav` step runs: the first time it passes the bound the chain jumps to
    /// its next `mode:` step after the `extnav` one (a STATUSTEXT says why); with
    /// no such step it is only reported. Acts once; returns true when it acted.
    pub fn escalate_on_uncertainty(
        &mut self,
        sigma_h_m: f64,
        bound_m: f64,
        out: &mut Vec<ResponseAction>,
    ) -> bool {
        if !self.navigate_on_companion || self.uncertainty_escalated {
            return false;
        }
        if sigma_h_m.is_finite() && sigma_h_m <= bound_m {
            return false;
        }
        self.uncertainty_escalated = true;
        let from = self
            .policy
            .steps
            .iter()
            .position(|s| *s == Step::ExtNav)
            .unwrap_or(0);
        let current = match self.state {
            ResponseState::Waiting { index } | ResponseState::Done { index } => index,
            ResponseState::Idle | ResponseState::Exhausted => usize::MAX,
        };
        let target = self
            .policy
            .steps
            .iter()
            .enumerate()
            .skip(from + 1)
            .find(|(_, s)| matches!(s, Step::Mode(_)))
            .map(|(i, _)| i);
        match target {
            // A mode step already running or done: nothing more to do.
            Some(i) if current != usize::MAX && current >= i => {
                out.push(ResponseAction::StatusText {
                    severity: Severity::Warning,
                    text: format!(
                        "driftguard: companion 1-sigma {sigma_h_m:.1} m > {bound_m:.1} m"
                    ),
                });
            }
            Some(i) => {
                let spec = self.policy.steps[i].spec();
                out.push(ResponseAction::StatusText {
                    severity: Severity::Critical,
                    text: format!(
                        "driftguard: companion 1-sigma {sigma_h_m:.1} m > {bound_m:.1} m, escalating to {spec}"
                    ),
                });
                self.start(i, out);
            }
            None => {
                out.push(ResponseAction::StatusText {
                    severity: Severity::Critical,
                    text: format!(
                        "driftguard: companion 1-sigma {sigma_h_m:.1} m > {bound_m:.1} m, no mode step to escalate to"
                    ),
                });
            }
        }
        true
    }

    /// The policy.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// The state.
    pub fn state(&self) -> ResponseState {
        self.state
    }

    /// Has an `ekf-source` step been started (navigate on the estimator)?
    pub fn navigate_on_estimator(&self) -> bool {
        self.navigate_on_estimator
    }

    /// Has a `mode:` step been accepted (the autopilot flies; no setpoints)?
    pub fn autopilot_in_control(&self) -> bool {
        self.autopilot_in_control
    }

    /// Did a command step get accepted (the attack is mitigated)?
    pub fn mitigated(&self) -> bool {
        matches!(self.state, ResponseState::Done { index }
            if self.policy.steps.get(index).is_some_and(|s| *s != Step::Alarm))
    }

    /// Back to idle (a new flight).
    pub fn reset(&mut self) {
        self.state = ResponseState::Idle;
        self.navigate_on_estimator = false;
        self.autopilot_in_control = false;
        self.navigate_on_companion = false;
        self.uncertainty_escalated = false;
    }

    /// The alarm latched: start the chain. `reason` goes into the
    /// STATUSTEXT (e.g. `bocpd q l=3`). Acts only from [`ResponseState::Idle`].
    pub fn on_alarm(&mut self, reason: &str, out: &mut Vec<ResponseAction>) {
        if self.state != ResponseState::Idle {
            return;
        }
        out.push(ResponseAction::StatusText {
            severity: Severity::Critical,
            text: format!("driftguard: GNSS spoofing suspected ({reason})"),
        });
        self.start(0, out);
    }

    /// The shell's outcome for `command`. Escalates on anything but
    /// ACCEPTED; ignored unless it is the command being waited for.
    pub fn on_outcome(
        &mut self,
        command: &Command,
        outcome: Outcome,
        out: &mut Vec<ResponseAction>,
    ) {
        let ResponseState::Waiting { index } = self.state else {
            return;
        };
        let Some(step) = self.policy.steps.get(index).copied() else {
            return;
        };
        if step.command().as_ref() != Some(command) {
            return;
        }
        if outcome.needs_escalation() {
            out.push(ResponseAction::StatusText {
                severity: Severity::Error,
                text: format!("driftguard: {} {}", step.spec(), outcome.name()),
            });
            self.start(index + 1, out);
        } else {
            if let Step::Mode(_) = step {
                self.autopilot_in_control = true;
            }
            out.push(ResponseAction::StatusText {
                severity: Severity::Notice,
                text: format!("driftguard: {} accepted", step.spec()),
            });
            self.state = ResponseState::Done { index };
        }
    }

    fn start(&mut self, index: usize, out: &mut Vec<ResponseAction>) {
        let Some(step) = self.policy.steps.get(index).copied() else {
            out.push(ResponseAction::StatusText {
                severity: Severity::Critical,
                text: "driftguard: response exhausted, no fallback accepted".to_string(),
            });
            self.state = ResponseState::Exhausted;
            return;
        };
        match step {
            Step::Alarm => {
                self.state = ResponseState::Done { index };
            }
            Step::ExtNav => {
                if !self.extnav_available {
                    out.push(ResponseAction::StatusText {
                        severity: Severity::Warning,
                        text: format!(
                            "driftguard: extnav skipped ({})",
                            self.extnav_unavailable_reason
                        ),
                    });
                    self.start(index + 1, out);
                    return;
                }
                if !self.navigate_on_companion {
                    self.navigate_on_companion = true;
                    out.push(ResponseAction::NavigateOnCompanion);
                }
                out.push(ResponseAction::Submit(Command::SetEkfSourceSet {
                    set: FALLBACK_SOURCE_SET,
                }));
                self.state = ResponseState::Waiting { index };
            }
            Step::EkfSource => {
                if !self.navigate_on_estimator {
                    self.navigate_on_estimator = true;
                    out.push(ResponseAction::NavigateOnEstimator);
                }
                out.push(ResponseAction::Submit(Command::SetEkfSourceSet {
                    set: FALLBACK_SOURCE_SET,
                }));
                self.state = ResponseState::Waiting { index };
            }
            Step::Mode(m) => {
                out.push(ResponseAction::Submit(Command::SetMode(m)));
                self.state = ResponseState::Waiting { index };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_chains_and_rejects_bad_steps() {
        let p = Policy::parse("ekf-source, mode:rtl").unwrap();
        assert_eq!(p.steps(), &[Step::EkfSource, Step::Mode(CopterMode::Rtl)]);
        assert_eq!(p.spec(), "ekf-source,mode:RTL");
        assert_eq!(Policy::parse("ALARM").unwrap(), Policy::alarm_only());
        assert!(matches!(
            Policy::parse("ekf-source,,alarm"),
            Err(PolicyError::EmptyStep { .. })
        ));
        assert!(matches!(
            Policy::parse("reboot"),
            Err(PolicyError::UnknownStep { step }) if step == "reboot"
        ));
        assert!(matches!(
            Policy::parse("mode:flip"),
            Err(PolicyError::UnknownMode { name, .. }) if name == "flip"
        ));
        assert!(matches!(
            Policy::parse("alarm,ekf-source"),
            Err(PolicyError::AlarmNotLast { .. })
        ));
    }

    #[test]
    fn alarm_only_reports_once() {
        let mut r = Response::new(Policy::alarm_only());
        let mut out = Vec::new();
        r.on_alarm("test", &mut out);
        assert_eq!(out.len(), 1);
        assert!(matches!(out[0], ResponseAction::StatusText { .. }));
        assert_eq!(r.state(), ResponseState::Done { index: 0 });
        assert!(!r.mitigated());
        out.clear();
        r.on_alarm("again", &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn ekf_source_switches_navigation_and_escalates_on_denial() {
        let mut r = Response::new(Policy::parse("ekf-source,mode:land").unwrap());
        let mut out = Vec::new();
        r.on_alarm("q", &mut out);
        let ekf = Command::SetEkfSourceSet { set: 2 };
        assert!(out.contains(&ResponseAction::NavigateOnEstimator));
        assert!(out.contains(&ResponseAction::Submit(ekf)));
        assert!(r.navigate_on_estimator());
        assert_eq!(r.state(), ResponseState::Waiting { index: 0 });
        out.clear();
        // An outcome for another command is ignored.
        r.on_outcome(
            &Command::SetMode(CopterMode::Rtl),
            Outcome::Denied,
            &mut out,
        );
        assert!(out.is_empty());
        r.on_outcome(&ekf, Outcome::Denied, &mut out);
        let land = Command::SetMode(CopterMode::Land);
        assert!(out.contains(&ResponseAction::Submit(land)));
        assert_eq!(r.state(), ResponseState::Waiting { index: 1 });
        out.clear();
        r.on_outcome(&land, Outcome::Accepted, &mut out);
        assert_eq!(r.state(), ResponseState::Done { index: 1 });
        assert!(r.autopilot_in_control());
        assert!(r.mitigated());
        // Navigation stays on the estimator after the escalation.
        assert!(r.navigate_on_estimator());
    }

    #[test]
    fn every_failure_kind_escalates_until_exhausted() {
        for o in [
            Outcome::Denied,
            Outcome::Failed,
            Outcome::Unsupported,
            Outcome::TimedOut,
        ] {
            let mut r = Response::new(Policy::parse("mode:rtl").unwrap());
            let mut out = Vec::new();
            r.on_alarm("q", &mut out);
            out.clear();
            r.on_outcome(&Command::SetMode(CopterMode::Rtl), o, &mut out);
            assert_eq!(r.state(), ResponseState::Exhausted, "{o:?}");
            assert!(!r.mitigated());
            assert!(!r.autopilot_in_control());
            assert!(
                out.iter()
                    .all(|a| matches!(a, ResponseAction::StatusText { .. }))
            );
            assert_eq!(out.len(), 2);
        }
    }

    #[test]
    fn reset_returns_to_idle() {
        let mut r = Response::new(Policy::parse("ekf-source").unwrap());
        let mut out = Vec::new();
        r.on_alarm("q", &mut out);
        r.reset();
        assert_eq!(r.state(), ResponseState::Idle);
        assert!(!r.navigate_on_estimator());
    }

    fn texts(out: &[ResponseAction]) -> Vec<String> {
        out.iter()
            .filter_map(|a| match a {
                ResponseAction::StatusText { text, .. } => Some(text.clone()),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn extnav_parses_and_sends_source_set_two_and_navigates_on_the_companion() {
        let p = Policy::parse("extnav, ekf-source, mode:land").unwrap();
        assert_eq!(
            p.steps(),
            &[Step::ExtNav, Step::EkfSource, Step::Mode(CopterMode::Land)]
        );
        assert_eq!(p.spec(), "extnav,ekf-source,mode:LAND");
        let ekf = Command::SetEkfSourceSet { set: 2 };
        assert_eq!(Step::ExtNav.command(), Some(ekf));
        let mut r = Response::new(p);
        r.set_extnav_available(true, "");
        let mut out = Vec::new();
        r.on_alarm("ins", &mut out);
        assert!(out.contains(&ResponseAction::NavigateOnCompanion));
        assert!(out.contains(&ResponseAction::Submit(ekf)));
        assert!(!out.contains(&ResponseAction::NavigateOnEstimator));
        assert!(r.navigate_on_companion());
        assert_eq!(r.state(), ResponseState::Waiting { index: 0 });
        out.clear();
        r.on_outcome(&ekf, Outcome::Accepted, &mut out);
        assert_eq!(r.state(), ResponseState::Done { index: 0 });
        assert!(r.mitigated());
        assert!(!r.autopilot_in_control());
    }

    #[test]
    fn extnav_without_the_filter_is_skipped_to_the_next_step_and_said() {
        let mut r = Response::new(Policy::parse("extnav,ekf-source,mode:land").unwrap());
        r.set_extnav_available(false, "not aligned");
        let mut out = Vec::new();
        r.on_alarm("q", &mut out);
        assert!(!r.navigate_on_companion());
        assert!(r.navigate_on_estimator());
        assert_eq!(r.state(), ResponseState::Waiting { index: 1 });
        assert!(
            texts(&out)
                .iter()
                .any(|t| t == "driftguard: extnav skipped (not aligned)"),
            "{out:?}"
        );
        assert!(!out.contains(&ResponseAction::NavigateOnCompanion));
    }

    #[test]
    fn extnav_denied_escalates_and_a_failed_rollback_escalates_too() {
        let ekf = Command::SetEkfSourceSet { set: 2 };
        let mut r = Response::new(Policy::parse("extnav,mode:land").unwrap());
        r.set_extnav_available(true, "");
        let mut out = Vec::new();
        r.on_alarm("q", &mut out);
        out.clear();
        r.on_outcome(&ekf, Outcome::Denied, &mut out);
        assert!(out.contains(&ResponseAction::Submit(Command::SetMode(CopterMode::Land))));
        let mut r = Response::new(Policy::parse("extnav,mode:land").unwrap());
        r.set_extnav_available(true, "");
        r.on_alarm("q", &mut out);
        out.clear();
        r.extnav_failed("no buffered state", &mut out);
        assert!(!r.navigate_on_companion());
        assert_eq!(r.state(), ResponseState::Waiting { index: 1 });
        assert!(out.contains(&ResponseAction::Submit(Command::SetMode(CopterMode::Land))));
    }

    #[test]
    fn uncertainty_past_the_bound_jumps_to_the_next_mode_step_once() {
        let ekf = Command::SetEkfSourceSet { set: 2 };
        let land = Command::SetMode(CopterMode::Land);
        let mut r = Response::new(Policy::parse("extnav,ekf-source,mode:land").unwrap());
        r.set_extnav_available(true, "");
        let mut out = Vec::new();
        // Before any extnav step: nothing.
        assert!(!r.escalate_on_uncertainty(50.0, 10.0, &mut out));
        r.on_alarm("q", &mut out);
        r.on_outcome(&ekf, Outcome::Accepted, &mut out);
        out.clear();
        assert!(!r.escalate_on_uncertainty(9.9, 10.0, &mut out));
        assert!(out.is_empty());
        assert!(r.escalate_on_uncertainty(10.1, 10.0, &mut out));
        assert!(out.contains(&ResponseAction::Submit(land)), "{out:?}");
        assert!(
            texts(&out)
                .iter()
                .any(|t| t.contains("10.1 m > 10.0 m, escalating to mode:LAND")),
            "{out:?}"
        );
        assert_eq!(r.state(), ResponseState::Waiting { index: 2 });
        // Still navigating on the companion (LAND uses the streamed estimate).
        assert!(r.navigate_on_companion());
        out.clear();
        assert!(!r.escalate_on_uncertainty(20.0, 10.0, &mut out));
        assert!(out.is_empty());
        r.on_outcome(&land, Outcome::Accepted, &mut out);
        assert!(r.autopilot_in_control());
        // A non-finite σ counts as past the bound; with no mode step it is reported.
        let mut r = Response::new(Policy::parse("extnav").unwrap());
        r.set_extnav_available(true, "");
        r.on_alarm("q", &mut out);
        out.clear();
        assert!(r.escalate_on_uncertainty(f64::NAN, 10.0, &mut out));
        assert!(texts(&out)[0].contains("no mode step"), "{out:?}");
        assert_eq!(r.state(), ResponseState::Waiting { index: 0 });
    }
}
