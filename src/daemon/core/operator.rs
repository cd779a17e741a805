//! What the vehicle's link asks of the companion itself: operator commands and TIMESYNC.
//!
//! # Operator command: GNSS back after the rollback
//! After the `extnav` rollback GNSS stays out of the companion's filter until the
//! operator says otherwise: a COMMAND_LONG (or COMMAND_INT) addressed to the
//! companion itself (target = the vehicle's system id, component 191) with
//! MAV_CMD_SET_EKF_SOURCE_SET (42007) and param1 = 1, from any sender on the
//! vehicle's link (a GCS's command is routed by the autopilot; the transport's
//! pinning keeps strangers out). The core calls [`Brain::resume_gnss`] and
//! answers the sender with COMMAND_ACK: ACCEPTED when a rollback had happened
//! (GNSS is applied again from the next tick; a `gnss_resumed` decision-log event
//! with the sender and one STATUSTEXT), DENIED when there is nothing to resume
//! (or 42007 names another source set), UNSUPPORTED for any other command to
//! component 191. Commands to the autopilot or to other systems are not ours and
//! get no answer. The autopilot's own source set is the operator's separate
//! command (42007 to component 1). Counted in
//! [`CoreStats::companion_commands`](super::CoreStats::companion_commands) and
//! [`CoreStats::gnss_resumes`](super::CoreStats::gnss_resumes).
//!
//! # TIMESYNC
//! A TIMESYNC request of the vehicle (`tc1` = 0, broadcast or to component 191:
//! PX4 sends them to map a companion's timestamps, its EKF2's external vision
//! included, into its own clock) is answered at once, to the requester, with `ts1`
//! echoed and `tc1` = our time in ns on the clock our ODOMETRY `time_usec` is on:
//! the latest accepted fix's (mapped) time plus the monotonic time `now` has
//! advanced since (MAVLink common.xml, TIMESYNC). So the offset PX4 estimates is
//! the link delay while the vehicle's clock is the fixes', and it takes up a
//! re-sync's mapping after a reboot. The shell's `now` itself (UNIX-based) would
//! make PX4 shift every estimate by decades. Before the first stamped fix there is
//! no such clock, and requests are counted unanswered
//! ([`CoreStats::timesyncs_unanswered`](super::CoreStats::timesyncs_unanswered)); PX4
//! asks again. Nothing else changes. A replay answers at the recorded times, and the
//! answers are dropped like all it sends.

use super::{Brain, Core, DaemonError};
use crate::link::frame::Outbox;
use crate::link::vocab::{
    CommandResult, CompanionCommand, MAV_CMD_SET_EKF_SOURCE_SET, Severity, TimesyncRequest,
};
use crate::monitor::decision_log::Event;
use crate::time::MonitorUs;

impl<B: Brain> Core<B> {
    /// A command addressed to the companion (see the module doc's "Operator
    /// command" section): MAV_CMD_SET_EKF_SOURCE_SET(1) re-admits GNSS through the
    /// brain (ACCEPTED after a rollback, DENIED before one), 42007 with another
    /// source set is DENIED, any other command UNSUPPORTED; the COMMAND_ACK goes
    /// to the sender.
    pub(super) fn companion_command(
        &mut self,
        now_us: MonitorUs,
        c: &CompanionCommand,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        self.stats.companion_commands += 1;
        let result = if c.is_resume_gnss() {
            // Both run: the companion's filter takes GNSS again, and a parameter the
            // response changed on the autopilot (PX4's EKF2_GPS_CTRL) is restored.
            let resumed = self.brain.resume_gnss(now_us);
            if self.px4_clear(now_us, out)? | resumed {
                CommandResult::Accepted
            } else {
                CommandResult::Denied
            }
        } else if c.command_id == MAV_CMD_SET_EKF_SOURCE_SET {
            CommandResult::Denied
        } else {
            CommandResult::Unsupported
        };
        match result {
            CommandResult::Accepted => {
                self.stats.gnss_resumes += 1;
                self.log.event(&Event::GnssResumed {
                    t_us: self.vehicle_us,
                    system_id: c.system_id,
                    component_id: c.component_id,
                })?;
                tracing::warn!(
                    system_id = c.system_id,
                    component_id = c.component_id,
                    "GNSS re-admitted into the companion filter by operator command"
                );
                out.command_ack(c, result);
                self.text(
                    Severity::Notice,
                    "driftguard: GNSS re-admitted by operator command",
                    out,
                );
            }
            CommandResult::Denied => {
                tracing::warn!(
                    system_id = c.system_id,
                    component_id = c.component_id,
                    param1 = c.param1,
                    "SET_EKF_SOURCE_SET to the companion denied (no rollback to resume, or not set 1)"
                );
                out.command_ack(c, result);
            }
            _ => {
                // A GCS asks every component it hears (capabilities, messages):
                // answered, not worth a warning.
                tracing::info!(
                    system_id = c.system_id,
                    component_id = c.component_id,
                    command = c.command_id,
                    "command to the companion unsupported"
                );
                out.command_ack(c, result);
            }
        }
        Ok(())
    }

    /// A TIMESYNC request of the vehicle, answered on the fixes' clock (see the module
    /// doc), or counted unanswered before the first stamped fix.
    pub(super) fn answer_timesync(
        &mut self,
        now_us: MonitorUs,
        r: &TimesyncRequest,
        out: &mut Outbox,
    ) {
        let Some((fix_us, at_us)) = self.last_fix_us else {
            self.stats.timesyncs_unanswered += 1;
            return;
        };
        self.stats.timesyncs_answered += 1;
        let ours = fix_us.saturating_add(now_us.saturating_sub(at_us));
        let tc1_ns = i64::try_from(ours.as_us().saturating_mul(1_000)).unwrap_or(i64::MAX);
        out.timesync_response(r, tc1_ns);
    }
}
