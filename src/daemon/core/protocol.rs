//! The core's side of the MAVLink command protocol: the queue of stream requests and
//! response commands, their (re)transmission through the [`CommandTracker`], their
//! outcomes, and what the brain asked for after a call.
//!
//! One command per MAV_CMD is in flight at a time (the protocol forbids two); the
//! queue drains as acks (or timeouts) come in. Every transmission is logged
//! (`command_sent`) before its frame is queued, every completion (`command_outcome`)
//! before the brain hears of it.

use super::{Brain, BrainOutput, Core, DaemonError};
#[cfg(doc)]
use crate::link::command::CommandTracker;
use crate::link::command::{Completion, Event as CmdEvent, Transmit};
use crate::link::frame::Outbox;
use crate::link::vocab::{Command, Severity};
use crate::monitor::Mode;
use crate::monitor::decision_log::Event;
use crate::monitor::watchdog::LinkState;
use crate::time::MonitorUs;

impl<B: Brain> Core<B> {
    /// The requests due now, onto the command queue.
    pub(super) fn queue_requests(&mut self, now_us: MonitorUs) {
        let mut due = Vec::new();
        self.requests.due(now_us, &mut due);
        self.pending.extend(due);
    }

    pub(super) fn completed(
        &mut self,
        now_us: MonitorUs,
        c: &Completion,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        let name = c.command.describe();
        self.log.event(&Event::CommandOutcome {
            t_us: self.vehicle_us,
            command: name.clone(),
            // Accepted without a MAV_RESULT: its data came, its ack did not.
            outcome: if c.outcome == crate::link::vocab::Outcome::Accepted && c.result.is_none() {
                "streaming".to_owned()
            } else {
                c.outcome.name().to_owned()
            },
            attempts: c.attempts,
        })?;
        if c.outcome.needs_escalation() {
            self.stats.not_accepted += 1;
        } else {
            self.stats.accepted += 1;
        }
        let is_response = matches!(
            c.command,
            Command::SetMode(_) | Command::SetPx4Mode(_) | Command::SetEkfSourceSet { .. }
        );
        if !is_response {
            self.requests.on_outcome(now_us, &c.command, c.outcome);
            // A refusal may wake a fallback (the next IMU message): queue it now.
            if !self.cfg.passive && self.watchdog.state() == LinkState::Connected {
                self.queue_requests(now_us);
            }
            if c.outcome.needs_escalation() {
                if self.refused_streams.insert(name.clone()) {
                    tracing::info!(command = %name, outcome = c.outcome.name(), "stream request not accepted (asked again with a back-off; said once per request)");
                } else {
                    tracing::debug!(command = %name, outcome = c.outcome.name(), attempts = c.attempts, "stream request not accepted again");
                }
            } else if self.refused_streams.remove(&name) {
                tracing::info!(command = %name, "stream request accepted after a refusal");
            }
            return Ok(());
        }
        if c.outcome.needs_escalation() {
            tracing::warn!(command = %name, outcome = c.outcome.name(), attempts = c.attempts, "response command finished");
        } else {
            tracing::info!(command = %name, outcome = c.outcome.name(), attempts = c.attempts, "response command finished");
        }
        let severity = if c.outcome.needs_escalation() {
            Severity::Critical
        } else {
            Severity::Notice
        };
        self.text(
            severity,
            &format!("driftguard: {name} {}", c.outcome.name()),
            out,
        );
        let c = &self.px4_outcome(now_us, c);
        let mut bo = std::mem::take(&mut self.scratch);
        bo.clear();
        self.brain.on_command_outcome(now_us, c, &mut bo);
        let r = self.apply(now_us, &bo, out);
        self.scratch = bo;
        r
    }

    pub(super) fn submit_pending(
        &mut self,
        now_us: MonitorUs,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        let (Some(target), Some(tracker)) = (self.target(), self.tracker.as_mut()) else {
            return Ok(());
        };
        // One stream request per MAV_CMD in flight (the protocol forbids two): the
        // queue drains as acks (or timeouts) come in.
        let mut sent = Vec::new();
        while let Some(cmd) = self.pending.front().copied() {
            if tracker.is_in_flight(cmd.command_id()) {
                break;
            }
            self.pending.pop_front();
            match tracker.submit(now_us, target, cmd) {
                Ok(tx) => sent.push(tx),
                Err(e) => {
                    // Asked again after the back-off.
                    self.requests
                        .on_outcome(now_us, &cmd, crate::link::vocab::Outcome::TimedOut);
                    self.log.event(&Event::CommandRefused {
                        t_us: self.vehicle_us,
                        command: cmd.describe(),
                        reason: e.to_string(),
                    })?;
                }
            }
        }
        for tx in sent {
            self.transmit(&tx, out)?;
        }
        Ok(())
    }

    /// The link is back: every command in flight goes again now.
    pub(super) fn resume_commands(
        &mut self,
        now_us: MonitorUs,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        let mut events = std::mem::take(&mut self.events);
        events.clear();
        if let Some(tracker) = self.tracker.as_mut() {
            tracker.resume(now_us, &mut events);
        }
        for e in &events {
            if let CmdEvent::Transmit(tx) = *e {
                self.transmit(&tx, out)?;
            }
        }
        self.events = events;
        Ok(())
    }

    /// Log one (re)transmission of a command and queue its COMMAND_LONG:
    /// the first send and every resend go through here.
    pub(super) fn transmit(&mut self, tx: &Transmit, out: &mut Outbox) -> Result<(), DaemonError> {
        self.log.event(&Event::CommandSent {
            t_us: self.vehicle_us,
            command: tx.command.describe(),
            confirmation: tx.confirmation,
        })?;
        out.command_long(tx.target, &tx.command, tx.confirmation);
        Ok(())
    }

    /// Ask for everything the tick needs (again): on connection, recovery, reboot.
    pub(super) fn request_streams(&mut self, now_us: MonitorUs) {
        self.pending.retain(|c| {
            !matches!(
                c,
                Command::SetMessageInterval { .. } | Command::RequestMessage { .. }
            )
        });
        if self.cfg.passive {
            return;
        }
        self.requests.restart(now_us);
        self.queue_requests(now_us);
    }

    /// The link is back: [`Requests::recover`], then queue what is due.
    pub(super) fn recover_streams(&mut self, now_us: MonitorUs) {
        if self.cfg.passive {
            return;
        }
        self.requests.recover(now_us);
        self.queue_requests(now_us);
    }

    /// Apply what the brain asked for, in this order: the decision line, the
    /// commands, the texts, the setpoint, the named values (the last one is the
    /// lockstep SITL's tick message, so everything else of this tick precedes it).
    pub(super) fn apply(
        &mut self,
        now_us: MonitorUs,
        bo: &BrainOutput,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        if let Some(line) = &bo.decision_line {
            self.log.decision(line, bo.is_event)?;
        }
        for e in &bo.events {
            self.log.event(e)?;
        }
        let target = self.target();
        // On PX4 some steps go another way (`px4.rs`); elsewhere all go as asked.
        let (commands, px4) = self.px4_route(&bo.commands);
        if let (Some(target), Some(tracker)) = (target, self.tracker.as_mut()) {
            let mut sent = Vec::new();
            let mut refused = Vec::new();
            for &cmd in &commands {
                match tracker.submit(now_us, target, cmd) {
                    Ok(tx) => sent.push(tx),
                    Err(e) => refused.push((cmd, e)),
                }
            }
            for tx in sent {
                // The alarm itself is the warning; its response's steps are info
                // unless one fails.
                tracing::info!(command = %tx.command.describe(), "response command sent");
                self.transmit(&tx, out)?;
            }
            for (cmd, e) in refused {
                self.log.event(&Event::CommandRefused {
                    t_us: self.vehicle_us,
                    command: cmd.describe(),
                    reason: e.to_string(),
                })?;
            }
        }
        if !px4.is_empty() {
            self.px4_take(now_us, px4, out)?;
        }
        for (severity, text) in &bo.texts {
            self.text(*severity, text, out);
        }
        // Per-tick messages carry the time of the fix they answer (a lockstep SITL
        // ignores a tick message stamped earlier than its current tick).
        let stamp_ms = self.stamp_ms(now_us);
        if let Some(est) = &bo.extnav {
            self.stream_extnav(now_us, est, out);
        }
        if let (Some(v), Some(target), Mode::Fly) = (bo.setpoint_ned_m_s, target, self.cfg.mode)
            && let Err(e) = out.velocity_setpoint_ned(target, stamp_ms, v)
        {
            tracing::warn!(%e, "setpoint not sent");
        }
        for &(name, value) in &bo.values {
            // A bad name or a non-finite value is not sent (nothing else to do).
            let _ = out.named_value_float(stamp_ms, name, value);
        }
        Ok(())
    }
}
