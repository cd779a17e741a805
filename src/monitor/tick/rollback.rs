//! The `extnav` step's rollback: the companion filter back to the change point
//! the latching detectors estimate ([`super`]'s module docs).

use super::Monitor;
use crate::monitor::detectors::Signal;
use crate::monitor::response::ResponseAction;

impl Monitor {
    /// After the response machine acted: an `extnav` step that just started gets
    /// its rollback (once); if the filter cannot roll back the step fails and the
    /// chain escalates.
    pub(super) fn after_response(&mut self, now_us: u64) {
        let started = self
            .decision
            .actions
            .contains(&ResponseAction::NavigateOnCompanion);
        if !started || self.rollback.is_some() {
            return;
        }
        let alarm_us = self.first_alarm_us.unwrap_or(now_us);
        let (change_point_us, detector, map_run_length) = self.change_point(alarm_us);
        let requested_us = change_point_us.saturating_sub(self.cfg.rollback_margin_us);
        match self.ins.roll_back(requested_us) {
            Ok(r) => {
                let rec = crate::monitor::decision::RollbackRecord {
                    alarm_us,
                    change_point_us,
                    detector,
                    map_run_length,
                    margin_us: self.cfg.rollback_margin_us,
                    requested_us,
                    reached_us: r.reached_us,
                    limited: r.limited,
                    dropped_gnss: r.dropped_gnss,
                    replayed_imu: r.replayed_imu,
                };
                if r.limited {
                    tracing::debug!(
                        requested_us,
                        reached_us = r.reached_us,
                        "change point older than the buffer: rolled back as far as it reaches"
                    );
                    self.decision.actions.push(ResponseAction::StatusText {
                        severity: crate::link::vocab::Severity::Warning,
                        text: format!(
                            "driftguard: change point older than the buffer, rolled back {:.1} s",
                            now_us.saturating_sub(r.reached_us) as f64 * 1e-6
                        ),
                    });
                }
                tracing::debug!(
                    change_point_us,
                    detector,
                    reached_us = r.reached_us,
                    dropped_gnss = r.dropped_gnss,
                    "companion filter rolled back; GNSS excluded"
                );
                self.rollback = Some(rec);
                self.decision.rollback = Some(rec);
                self.decision.extnav = self.ins.estimate(now_us);
            }
            Err(e) => {
                tracing::debug!(error = %e, "companion filter rollback failed");
                self.response
                    .extnav_failed(&e.to_string(), &mut self.decision.actions);
            }
        }
    }

    /// The earliest change-point estimate over the latching detectors (the
    /// primary and, when it is the any-of, its members that counted) that carried a
    /// BOCPD MAP run length at their first alarm: (time, label, run length); the
    /// alarm time itself when none did. Detectors that did not latch the monitor
    /// are left out: one that false-alarmed at take-off would otherwise pull the
    /// rollback to the start of the buffer.
    fn change_point(&self, alarm_us: u64) -> (u64, &'static str, u64) {
        let primary_any_of = self
            .slots
            .get(self.cfg.primary)
            .is_some_and(|s| s.signal == Signal::AnyOf);
        let mut best = (alarm_us, "none", 0u64);
        for (i, slot) in self.slots.iter().enumerate() {
            let member = i == self.cfg.primary
                || (primary_any_of
                    && crate::monitor::detectors::ANY_OF_MEMBERS.contains(&slot.label)
                    && self.slot_counted[i]);
            if !member {
                continue;
            }
            if let Some(Some((t, l))) = self.slot_change_point.get(i)
                && (*t < best.0 || best.1 == "none")
            {
                best = (*t, slot.label, *l);
            }
        }
        best
    }
}
