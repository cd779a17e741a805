//! The core on a PX4 vehicle: while the vehicle's HEARTBEAT says MAV_AUTOPILOT_PX4 the
//! response's commands are sent the way PX4 understands them. On any other autopilot
//! nothing here acts and every command goes out as the brain asked.
//!
//! # Mode steps
//! `DO_SET_MODE(m)` of a `mode:NAME` step goes out as PX4's mode
//! ([`Px4Mode::for_copter`]: param2 main mode, param3 sub mode); its outcome reaches
//! the brain as the step's own command, so the response machine escalates as on
//! ArduPilot. Once accepted, the HEARTBEAT's `custom_mode` (PX4's encoding) confirms
//! it: a `mode_confirmed` line, or a warning after [`MODE_CONFIRM_US`]. A step PX4 has
//! no equivalent for is said at the first PX4 HEARTBEAT (console, STATUSTEXT and a
//! `step_refused` line) and, when the chain reaches it, ends as `unsupported` without
//! being sent, so the chain falls to its next step.
//!
//! # GNSS out of EKF2
//! `ekf-source` and `extnav` send SET_EKF_SOURCE_SET 2 on ArduPilot; on PX4 the core
//! turns GNSS fusion off instead, by the parameter protocol: PARAM_REQUEST_READ
//! EKF2_GPS_CTRL (the value before), the record of that value written to the state file
//! (when the monitor has one), then PARAM_SET EKF2_GPS_CTRL = 0. The PARAM_VALUE echo
//! is the acknowledgement: the value asked is `accepted`, another value `denied`; each
//! request goes again after the command protocol's ack timeout, up to its attempts,
//! then `timed_out` (the record stays: the PARAM_SET may have been applied). The brain
//! hears the outcome as the step's SET_EKF_SOURCE_SET(2). A read that is never
//! answered records PX4's default, 7.
//!
//! # The restore
//! When the alarm is cleared (the operator's command to the companion,
//! MAV_CMD_SET_EKF_SOURCE_SET 1: `operator.rs`; or `driftguard monitor
//! --clear-alarm`, which marks the record's restore due in the state file for the next
//! start) the value before is set again by PARAM_SET and, once its PARAM_VALUE
//! confirms it, the record is removed and said. A restore due at start goes at the
//! first PX4 HEARTBEAT. Until confirmed, every [`RESTORE_REMINDER_US`] the core says it
//! on the console and as STATUSTEXT and tries again: a persistent parameter change is
//! never left behind silently.

use std::sync::Arc;

use super::{Brain, Core, DaemonError};
use crate::daemon::state::{PersistedParam, StateStore};
use crate::link::command::Completion;
use crate::link::frame::Outbox;
use crate::link::vocab::{
    Command, CommandResult, EKF2_GPS_CTRL, EKF2_GPS_CTRL_DEFAULT, Heartbeat, MAV_PARAM_TYPE_INT32,
    Outcome, ParamEncoding, ParamValue, Px4Mode, Severity,
};
use crate::monitor::decision_log::Event;
use crate::monitor::px4::unsupported_steps;
use crate::monitor::{Policy, Step};
use crate::time::MonitorUs;

/// How often an unconfirmed restore is said and tried again (µs).
pub const RESTORE_REMINDER_US: u64 = 60_000_000;
/// How long after an accepted PX4 mode change its HEARTBEAT may take (µs).
pub const MODE_CONFIRM_US: u64 = 3_000_000;

/// What a parameter request is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Purpose {
    /// The value before the fallback.
    Read,
    /// The fallback's PARAM_SET 0.
    Fallback,
    /// The restore's PARAM_SET of the value before.
    Restore,
}

impl Purpose {
    fn name(self) -> &'static str {
        match self {
            Self::Read => "read",
            Self::Fallback => "fallback",
            Self::Restore => "restore",
        }
    }
}

/// The parameter request in flight.
#[derive(Debug, Clone, Copy)]
struct Request {
    purpose: Purpose,
    /// The brain's command the fallback answers.
    command: Command,
    /// First transmission of the fallback (the read included), µs.
    first_us: MonitorUs,
    /// Latest transmission, µs.
    sent_us: MonitorUs,
    /// Transmissions of this request.
    attempts: u8,
}

/// The core's PX4 state (see the module doc).
#[derive(Debug, Default)]
pub(super) struct Px4State {
    /// The vehicle's latest HEARTBEAT says PX4.
    active: bool,
    /// The steps PX4 cannot do have been said.
    announced: bool,
    store: Option<Arc<StateStore>>,
    /// EKF2_GPS_CTRL changed by the response and not restored yet.
    held: Option<PersistedParam>,
    request: Option<Request>,
    /// An accepted mode step waiting for its HEARTBEAT: (mode, accepted at µs).
    confirming: Option<(Px4Mode, MonitorUs)>,
    /// When the unconfirmed restore was last said (µs).
    reminded_us: Option<MonitorUs>,
    /// A restore round has gone (so an unconfirmed one is said).
    restore_tried: bool,
}

impl<B: Brain> Core<B> {
    /// Keep the record of a parameter the response changes in `store` (the state
    /// file of `driftguard monitor`), and take up a record a previous session left:
    /// its restore goes at the first PX4 HEARTBEAT when due, else when the alarm is
    /// cleared.
    #[must_use]
    pub fn with_state_store(mut self, store: Arc<StateStore>) -> Self {
        self.px4.held = store
            .snapshot()
            .params
            .into_iter()
            .find(|p| p.name == EKF2_GPS_CTRL);
        if let Some(h) = &self.px4.held {
            tracing::warn!(
                "{}; restored when the alarm is cleared{}",
                h.describe(),
                if h.restore_due { " (due now)" } else { "" }
            );
        }
        self.px4.store = Some(store);
        self
    }

    /// The parameter record kept for a restore, if any.
    #[must_use]
    pub fn changed_param(&self) -> Option<&PersistedParam> {
        self.px4.held.as_ref()
    }

    /// Each HEARTBEAT: whether the vehicle is PX4; at the first PX4 one the steps it
    /// cannot do are said and a due restore starts; an accepted mode is confirmed.
    pub(super) fn px4_heartbeat(
        &mut self,
        now_us: MonitorUs,
        hb: &Heartbeat,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        self.px4.active = hb.is_px4();
        if !self.px4.active {
            return Ok(());
        }
        if !self.px4.announced {
            self.px4.announced = true;
            self.px4_announce(out)?;
            if self.px4.held.as_ref().is_some_and(|h| h.restore_due) {
                self.px4_restore(now_us, out)?;
            }
        }
        if let Some((mode, _)) = self.px4.confirming
            && hb.px4_mode().is_some_and(|m| mode.matches(m))
        {
            self.px4.confirming = None;
            tracing::info!(mode = %mode.name(), "PX4 mode confirmed by HEARTBEAT");
            self.log.event(&Event::ModeConfirmed {
                t_us: self.vehicle_us,
                mode: mode.name(),
            })?;
        }
        Ok(())
    }

    /// The policy's steps PX4 has no equivalent for, said once (console, STATUSTEXT,
    /// decision log).
    fn px4_announce(&mut self, out: &mut Outbox) -> Result<(), DaemonError> {
        let Ok(policy) = Policy::parse(&self.cfg.response_text) else {
            return Ok(());
        };
        for step in unsupported_steps(&policy) {
            let spec = step.spec();
            let reason = "PX4 has no equivalent mode".to_owned();
            tracing::warn!(step = %spec, "{reason}: the chain falls to the next step there");
            self.text(
                Severity::Warning,
                &format!("driftguard: {spec}: no PX4 equivalent"),
                out,
            );
            self.log.event(&Event::StepRefused {
                t_us: self.vehicle_us,
                step: spec,
                reason,
            })?;
        }
        Ok(())
    }

    /// The brain's response commands: (those for the command protocol, PX4's modes
    /// translated; those the PX4 side handles: [`Core::px4_take`]). Unchanged when
    /// the vehicle is not PX4.
    pub(super) fn px4_route(&self, commands: &[Command]) -> (Vec<Command>, Vec<Command>) {
        if !self.px4.active {
            return (commands.to_vec(), Vec::new());
        }
        let mut protocol = Vec::new();
        let mut ours = Vec::new();
        for &c in commands {
            match c {
                Command::SetMode(m) => match Px4Mode::for_copter(m) {
                    Some(p) => protocol.push(Command::SetPx4Mode(p)),
                    None => ours.push(c),
                },
                Command::SetEkfSourceSet { .. } => ours.push(c),
                _ => protocol.push(c),
            }
        }
        (protocol, ours)
    }

    /// The commands [`Core::px4_route`] kept: a mode PX4 cannot fly ends
    /// `unsupported` (the chain falls to its next step), SET_EKF_SOURCE_SET starts
    /// the EKF2_GPS_CTRL change.
    pub(super) fn px4_take(
        &mut self,
        now_us: MonitorUs,
        commands: Vec<Command>,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        for c in commands {
            match c {
                Command::SetMode(m) => {
                    let step = Step::Mode(m).spec();
                    tracing::warn!(step = %step, "PX4 has no equivalent mode: not sent");
                    self.log.event(&Event::StepRefused {
                        t_us: self.vehicle_us,
                        step,
                        reason: "PX4 has no equivalent mode".to_owned(),
                    })?;
                    let done = Completion {
                        command: c,
                        outcome: Outcome::Unsupported,
                        result: Some(CommandResult::Unsupported),
                        attempts: 0,
                        first_sent_us: now_us,
                        completed_us: now_us,
                    };
                    self.completed(now_us, &done, out)?;
                }
                _ => {
                    let known = self.px4.held.is_some();
                    let purpose = if known {
                        Purpose::Fallback
                    } else {
                        Purpose::Read
                    };
                    if let Some(h) = self.px4.held.as_mut() {
                        h.restore_due = false;
                    }
                    self.px4_persist();
                    self.px4_start(now_us, purpose, c, out)?;
                }
            }
        }
        Ok(())
    }

    /// A mode step's completion as the brain knows the command (PX4's mode back to
    /// the step's ArduCopter name); an accepted PX4 mode waits for its HEARTBEAT.
    pub(super) fn px4_outcome(&mut self, now_us: MonitorUs, c: &Completion) -> Completion {
        let Command::SetPx4Mode(p) = c.command else {
            return *c;
        };
        if c.outcome == Outcome::Accepted {
            self.px4.confirming = Some((p, now_us));
        }
        match p.copter() {
            Some(m) => Completion {
                command: Command::SetMode(m),
                ..*c
            },
            None => *c,
        }
    }

    /// The operator cleared the alarm: a changed parameter is restored (true when
    /// there was one).
    pub(super) fn px4_clear(
        &mut self,
        now_us: MonitorUs,
        out: &mut Outbox,
    ) -> Result<bool, DaemonError> {
        let Some(h) = self.px4.held.as_mut() else {
            return Ok(false);
        };
        h.restore_due = true;
        self.px4_persist();
        self.px4.reminded_us = None;
        // A fallback PARAM_SET in flight finishes first (the brain hears its outcome),
        // then the restore goes ([`Core::px4_finish`]).
        let fallback_in_flight = self
            .px4
            .request
            .is_some_and(|r| r.purpose == Purpose::Fallback);
        if self.px4.active && !fallback_in_flight {
            self.px4_restore(now_us, out)?;
        }
        Ok(true)
    }

    /// Write the record (or its absence) to the state file, if there is one.
    fn px4_persist(&self) {
        let Some(store) = &self.px4.store else {
            return;
        };
        if let Err(e) = store.set_param(EKF2_GPS_CTRL, self.px4.held.clone()) {
            tracing::error!(%e, "state file: the EKF2_GPS_CTRL record is not saved");
        }
    }

    /// A new request (replacing any in flight), sent now.
    fn px4_start(
        &mut self,
        now_us: MonitorUs,
        purpose: Purpose,
        command: Command,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        let first_us = match self.px4.request {
            Some(r) if purpose == Purpose::Fallback && r.purpose == Purpose::Read => r.first_us,
            _ => now_us,
        };
        self.px4.restore_tried |= purpose == Purpose::Restore;
        self.px4.request = Some(Request {
            purpose,
            command,
            first_us,
            sent_us: now_us,
            attempts: 0,
        });
        self.px4_send(now_us, out)
    }

    /// (Re)transmit the request in flight.
    fn px4_send(&mut self, now_us: MonitorUs, out: &mut Outbox) -> Result<(), DaemonError> {
        let to = self.target();
        let (Some(r), Some(to)) = (self.px4.request.as_mut(), to) else {
            return Ok(());
        };
        r.attempts = r.attempts.saturating_add(1);
        r.sent_us = now_us;
        let r = *r;
        let value = match (r.purpose, &self.px4.held) {
            (Purpose::Read, _) => None,
            (Purpose::Fallback, _) => Some(0),
            (Purpose::Restore, Some(h)) => Some(h.original),
            (Purpose::Restore, None) => return Ok(()),
        };
        self.log.event(&Event::ParamSent {
            t_us: self.vehicle_us,
            name: EKF2_GPS_CTRL.to_owned(),
            purpose: r.purpose.name().to_owned(),
            value,
            attempt: r.attempts,
        })?;
        let built = match value {
            None => out.param_request_read(to, EKF2_GPS_CTRL),
            Some(v) => {
                let ty = self
                    .px4
                    .held
                    .as_ref()
                    .map_or(MAV_PARAM_TYPE_INT32, |h| h.param_type);
                out.param_set(to, EKF2_GPS_CTRL, ParamEncoding::Bytewise.encode(ty, v), ty)
            }
        };
        if let Err(e) = built {
            tracing::error!(%e, "EKF2_GPS_CTRL request not built");
        }
        Ok(())
    }

    /// A PARAM_VALUE of the vehicle: EKF2_GPS_CTRL answers the request in flight.
    pub(super) fn px4_param(
        &mut self,
        now_us: MonitorUs,
        p: &ParamValue,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        let Some(r) = self.px4.request else {
            return Ok(());
        };
        if !self.px4.active || p.name != EKF2_GPS_CTRL {
            return Ok(());
        }
        let value = ParamEncoding::Bytewise.decode(p.param_type, p.value) as i64;
        match r.purpose {
            Purpose::Read => {
                self.px4_param_log(r, "read", Some(value))?;
                self.px4.held = Some(PersistedParam {
                    name: EKF2_GPS_CTRL.to_owned(),
                    original: value,
                    set_to: 0,
                    param_type: p.param_type,
                    restore_due: false,
                });
                self.px4_persist();
                self.px4_start(now_us, Purpose::Fallback, r.command, out)
            }
            Purpose::Fallback => {
                self.px4.request = None;
                let accepted = value == 0;
                let outcome = if accepted {
                    Outcome::Accepted
                } else {
                    Outcome::Denied
                };
                if !accepted && self.px4.held.as_ref().is_some_and(|h| h.original == value) {
                    // Nothing changed: nothing to restore.
                    self.px4.held = None;
                    self.px4_persist();
                }
                self.px4_param_log(r, outcome.name(), Some(value))?;
                self.px4_finish(now_us, r, outcome, out)
            }
            Purpose::Restore => self.px4_restored(now_us, r, value, out),
        }
    }

    /// The restore's PARAM_VALUE: the value before = confirmed (the record goes).
    fn px4_restored(
        &mut self,
        now_us: MonitorUs,
        r: Request,
        value: i64,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        let Some(h) = self.px4.held.clone() else {
            self.px4.request = None;
            return Ok(());
        };
        self.px4.request = None;
        if value == h.original {
            self.px4_param_log(r, "accepted", Some(value))?;
            self.px4.held = None;
            self.px4.reminded_us = None;
            self.px4_persist();
            tracing::info!("EKF2_GPS_CTRL restored to {value}");
            self.text(
                Severity::Notice,
                &format!("driftguard: EKF2_GPS_CTRL restored to {value}"),
                out,
            );
        } else {
            self.px4_param_log(r, "denied", Some(value))?;
            self.px4_remind(now_us, out);
        }
        Ok(())
    }

    fn px4_param_log(
        &mut self,
        r: Request,
        outcome: &str,
        value: Option<i64>,
    ) -> Result<(), DaemonError> {
        self.log.event(&Event::ParamOutcome {
            t_us: self.vehicle_us,
            name: EKF2_GPS_CTRL.to_owned(),
            purpose: r.purpose.name().to_owned(),
            outcome: outcome.to_owned(),
            value,
            attempts: r.attempts,
        })?;
        Ok(())
    }

    /// The fallback's outcome to the brain, as its SET_EKF_SOURCE_SET(2).
    fn px4_finish(
        &mut self,
        now_us: MonitorUs,
        r: Request,
        outcome: Outcome,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        let c = Completion {
            command: r.command,
            outcome,
            result: match outcome {
                Outcome::Accepted => Some(CommandResult::Accepted),
                Outcome::Denied => Some(CommandResult::Denied),
                _ => None,
            },
            attempts: r.attempts,
            first_sent_us: r.first_us,
            completed_us: now_us,
        };
        if outcome.needs_escalation() {
            self.stats.not_accepted += 1;
            tracing::warn!(
                outcome = outcome.name(),
                "PARAM_SET EKF2_GPS_CTRL = 0 finished"
            );
        } else {
            self.stats.accepted += 1;
            tracing::info!("GNSS out of EKF2: EKF2_GPS_CTRL = 0 confirmed");
        }
        let severity = if outcome.needs_escalation() {
            Severity::Critical
        } else {
            Severity::Notice
        };
        self.text(
            severity,
            &format!("driftguard: EKF2_GPS_CTRL=0 {}", outcome.name()),
            out,
        );
        let mut bo = std::mem::take(&mut self.scratch);
        bo.clear();
        self.brain.on_command_outcome(now_us, &c, &mut bo);
        let res = self.apply(now_us, &bo, out);
        self.scratch = bo;
        res?;
        // Cleared while the fallback was in flight: the restore goes now.
        let due = self.px4.held.as_ref().is_some_and(|h| h.restore_due);
        if due && self.px4.active && self.px4.request.is_none() {
            self.px4_restore(now_us, out)?;
        }
        Ok(())
    }

    /// Start the restore of the held EKF2_GPS_CTRL (a PARAM_SET of the value kept).
    fn px4_restore(&mut self, now_us: MonitorUs, out: &mut Outbox) -> Result<(), DaemonError> {
        self.px4_start(
            now_us,
            Purpose::Restore,
            Command::SetEkfSourceSet { set: 1 },
            out,
        )
    }

    /// The request's resends and timeout, the mode confirmation's deadline and the
    /// unconfirmed restore's reminder (each call of [`Core::advance`]).
    pub(super) fn px4_poll(
        &mut self,
        now_us: MonitorUs,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        if let Some((mode, since)) = self.px4.confirming
            && now_us.saturating_sub(since) >= MODE_CONFIRM_US
        {
            self.px4.confirming = None;
            tracing::warn!(mode = %mode.name(), "PX4 accepted the mode but its HEARTBEAT does not show it");
            self.text(
                Severity::Warning,
                &format!("driftguard: {} accepted, HEARTBEAT differs", mode.name()),
                out,
            );
        }
        if let Some(r) = self.px4.request
            && now_us.saturating_sub(r.sent_us) >= self.cfg.commands.ack_timeout_us
        {
            if r.attempts < self.cfg.commands.max_attempts {
                self.px4_send(now_us, out)?;
            } else {
                self.px4_timed_out(now_us, r, out)?;
            }
        }
        let due = self.px4.held.as_ref().is_some_and(|h| h.restore_due);
        let reminder_due = self
            .px4
            .reminded_us
            .is_none_or(|t| now_us.saturating_sub(t) >= RESTORE_REMINDER_US);
        if due && self.px4.restore_tried && self.px4.request.is_none() && reminder_due {
            self.px4_remind(now_us, out);
            if self.px4.active {
                self.px4_restore(now_us, out)?;
            }
        }
        Ok(())
    }

    /// Every attempt of `r` went unanswered.
    fn px4_timed_out(
        &mut self,
        now_us: MonitorUs,
        r: Request,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        self.px4.request = None;
        self.px4_param_log(r, "timed_out", None)?;
        match r.purpose {
            Purpose::Read => {
                tracing::warn!(
                    "EKF2_GPS_CTRL not read: PX4's default {EKF2_GPS_CTRL_DEFAULT} is what the clear restores"
                );
                self.px4.held = Some(PersistedParam {
                    name: EKF2_GPS_CTRL.to_owned(),
                    original: EKF2_GPS_CTRL_DEFAULT,
                    set_to: 0,
                    param_type: MAV_PARAM_TYPE_INT32,
                    restore_due: false,
                });
                self.px4_persist();
                self.px4_start(now_us, Purpose::Fallback, r.command, out)
            }
            Purpose::Fallback => self.px4_finish(now_us, r, Outcome::TimedOut, out),
            Purpose::Restore => {
                self.px4_remind(now_us, out);
                Ok(())
            }
        }
    }

    /// Say that the restore is not confirmed (console and STATUSTEXT), at most once
    /// per [`RESTORE_REMINDER_US`].
    fn px4_remind(&mut self, now_us: MonitorUs, out: &mut Outbox) {
        let Some(h) = &self.px4.held else {
            return;
        };
        if self
            .px4
            .reminded_us
            .is_some_and(|t| now_us.saturating_sub(t) < RESTORE_REMINDER_US)
        {
            return;
        }
        let text = format!(
            "driftguard: EKF2_GPS_CTRL={} restore unconfirmed",
            h.original
        );
        tracing::warn!(
            "{text}: asked again every {} s",
            RESTORE_REMINDER_US / 1_000_000
        );
        self.px4.reminded_us = Some(now_us);
        if self.system_id.is_some() {
            self.text(Severity::Critical, &text, out);
        }
    }
}
