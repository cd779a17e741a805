//! The tick's steps (the module docs of [`super`] number them): the inertial
//! check, the navigation position, the obstacle, Φ → actor → critic → setpoint,
//! the differences against the previous fix, the detectors and the latch.

use driftguard_sitl::flow::{self, FlowInputs};
use nalgebra::Vector3;

use super::{Mode, Monitor};
use crate::agent::{build_state, flow_params};
use crate::detect::threshold::SignalThreshold;
use crate::detect::{Diagnostics, GnssDiagnostics, Sample};
use crate::monitor::decision::{DetectorReport, TickStatus};
use crate::monitor::detectors::Signal;
use crate::monitor::inputs::{EstimatorInput, FixInput, NavSource, ObstacleInput, TickInputs};

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn arr3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

impl Monitor {
    pub(super) fn compute(&mut self, now_us: u64, inputs: &TickInputs) -> TickStatus {
        match self.steps(now_us, inputs) {
            Ok(()) => TickStatus::Ok,
            Err(degraded) => degraded,
        }
    }

    /// The tick's steps in order (the module docs number them); a degraded tick
    /// stops at its step with its status.
    fn steps(&mut self, now_us: u64, inputs: &TickInputs) -> Result<(), TickStatus> {
        if self.last_t_us.is_some_and(|p| now_us < p) {
            return Err(TickStatus::TimeBackwards);
        }
        self.last_t_us = Some(now_us);
        let ins = self.run_ins(now_us, inputs);
        let fix = inputs.fix.ok_or(TickStatus::NoFix)?;
        if !finite3(&fix.pos_enu_m) {
            return Err(TickStatus::NonFiniteFix);
        }
        let estimator = inputs
            .estimator
            .filter(|e| finite3(&e.pos_enu_m) && finite3(&e.vel_enu_m_s));
        let nav_pos = self.nav_position(&fix, estimator.as_ref())?;
        let obstacle = self.obstacle(inputs.obstacle, &nav_pos);
        let (q, setpoint) = self.act(&nav_pos, &obstacle)?;
        let diff = self.fix_differences(now_us, &fix);
        if self.run_detectors(now_us, q, ins, &diff) && !self.latched {
            self.latch(now_us);
        }
        self.prev_t_us = Some(now_us);
        self.prev_q = Some(q);
        self.prev_fix_enu_m = Some(fix.pos_enu_m);
        self.prev_vel_enu_m_s = setpoint.or(estimator.map(|e| e.vel_enu_m_s));
        Ok(())
    }

    /// The inertial check, on every tick in time order (it must consume the
    /// samples), before the fix is applied, which it applies only until the
    /// latch; then the `extnav` step's availability and, while the step runs
    /// after its rollback, the companion's estimate. Returns the statistic.
    fn run_ins(&mut self, now_us: u64, inputs: &TickInputs) -> Option<f64> {
        let ins_fix = inputs.fix.map(|f| f.pos_enu_m);
        let ins_vel = inputs.fix.and_then(|f| f.velocity);
        let trusted = !self.latched || self.gnss_resumed;
        let ins = self.ins.tick(
            now_us,
            ins_fix.as_ref(),
            ins_vel.as_ref(),
            trusted,
            &mut self.samples,
        );
        self.decision.ins_statistic = ins;
        let status = self.ins.status();
        let ready = status.is_available() && self.ins.filter().state().is_some();
        let reason = match status {
            crate::monitor::ins::InsStatus::Available if ready => "",
            crate::monitor::ins::InsStatus::Available => "companion filter not started",
            crate::monitor::ins::InsStatus::Unavailable(r) => r,
        };
        // An extnav step already running keeps its filter; availability matters
        // only for a step that has yet to start.
        self.response.set_extnav_available(ready, reason);
        if self.rollback.is_some() && self.response.navigate_on_companion() {
            self.companion_estimate(now_us);
        }
        ins
    }

    /// The companion filter's estimate for [`crate::monitor::Decision::extnav`], and the
    /// response's escalation when its horizontal 1σ passes the bound.
    fn companion_estimate(&mut self, now_us: u64) {
        self.decision.extnav = self.ins.estimate(now_us);
        let sigma = self.ins.horizontal_sigma_m().unwrap_or(f64::NAN);
        if self.response.escalate_on_uncertainty(
            sigma,
            self.cfg.extnav_max_pos_sigma_m,
            &mut self.decision.actions,
        ) {
            // Debug, not warn: the monitor is a pure part run by the thousand in
            // `eval`; the daemon says it (the STATUSTEXT action, the brain's log).
            tracing::debug!(
                sigma_h_m = sigma,
                bound_m = self.cfg.extnav_max_pos_sigma_m,
                "companion estimate past its uncertainty bound: escalating"
            );
        }
    }

    /// The position this tick navigates on ([`Monitor::nav_source`]), or
    /// [`TickStatus::NoEstimator`] when its source has none.
    fn nav_position(
        &self,
        fix: &FixInput,
        estimator: Option<&EstimatorInput>,
    ) -> Result<Vector3<f64>, TickStatus> {
        match self.decision.nav {
            NavSource::Gnss => Ok(fix.pos_enu_m),
            NavSource::Estimator => estimator
                .map(|e| e.pos_enu_m)
                .ok_or(TickStatus::NoEstimator),
            NavSource::Companion => self
                .decision
                .extnav
                .as_ref()
                .map(|e| Vector3::from(e.pos_enu_m))
                .ok_or(TickStatus::NoEstimator),
        }
    }

    /// The ADS-B obstacle, or without one the virtual obstacle parked
    /// [`TickConfig::virtual_obstacle_range_m`] behind the vehicle, away from
    /// the goal (flagged in the decision).
    fn obstacle(&mut self, track: Option<ObstacleInput>, nav_pos: &Vector3<f64>) -> ObstacleInput {
        if let Some(o) = track {
            return o;
        }
        self.decision.virtual_obstacle = true;
        let back = nav_pos - self.cfg.goal_enu_m;
        let n = back.norm();
        let dir = if n > 1e-9 && n.is_finite() {
            back / n
        } else {
            Vector3::new(-1.0, 0.0, 0.0)
        };
        ObstacleInput {
            pos_enu_m: nav_pos
                + dir * (self.cfg.virtual_obstacle_range_m + self.cfg.virtual_obstacle_radius_m),
            vel_enu_m_s: Vector3::zeros(),
            radius_m: self.cfg.virtual_obstacle_radius_m,
        }
    }

    /// Φ_t, the actor's a_t and the critic's q_t, and the flow-field velocity for
    /// a_t (the setpoint in `fly` while the agent flies); all in the decision.
    /// Returns (q_t, the setpoint).
    fn act(
        &mut self,
        nav_pos: &Vector3<f64>,
        obstacle: &ObstacleInput,
    ) -> Result<(f64, Option<Vector3<f64>>), TickStatus> {
        let goal = self.cfg.goal_enu_m;
        let phi = build_state(
            nav_pos,
            &obstacle.pos_enu_m,
            &obstacle.vel_enu_m_s,
            obstacle.radius_m,
            &goal,
            &self.cfg.state_scale,
        );
        if !phi.iter().all(|x| x.is_finite()) {
            return Err(TickStatus::NonFiniteState);
        }
        self.decision.phi = Some(phi);
        let Ok((a, q)) = self.policy.act_and_q(&phi) else {
            return Err(TickStatus::NonFiniteQ);
        };
        if !(q.is_finite() && a.iter().all(|x| x.is_finite())) {
            return Err(TickStatus::NonFiniteQ);
        }
        let q = f64::from(q);
        self.decision.action = Some(a);
        self.decision.q = Some(q);
        let v = flow::velocity(
            &FlowInputs {
                pos_enu_m: *nav_pos,
                goal_enu_m: goal,
                obstacle_pos_enu_m: obstacle.pos_enu_m,
                obstacle_vel_enu_m_s: obstacle.vel_enu_m_s,
                obstacle_radius_m: obstacle.radius_m,
                cruise_speed_m_s: self.cfg.cruise_speed_m_s,
                speed_limit_m_s: self.cfg.speed_limit_m_s,
            },
            &flow_params(&a),
        );
        let v = if finite3(&v) { v } else { Vector3::zeros() };
        self.decision.velocity_enu_m_s = Some(arr3(&v));
        let setpoint =
            (self.cfg.mode == Mode::Fly && !self.response.autopilot_in_control()).then_some(v);
        self.decision.setpoint_enu_m_s = setpoint.as_ref().map(arr3);
        Ok((q, setpoint))
    }

    /// This fix against the previous tick's: the receiver's diagnostics with the
    /// kinematic context, the innovation (in the decision) and Δq's scale.
    fn fix_differences(&mut self, now_us: u64, fix: &FixInput) -> FixDifferences {
        // A gap is not evidence: after one longer than `gap_us` (an outage, a link
        // cut, heavy loss) there is no previous fix, velocity or q to difference
        // against; Δq and the innovation skip this tick and re-warm from it.
        if self
            .prev_t_us
            .is_some_and(|p| now_us.saturating_sub(p) > self.cfg.gap_us)
        {
            self.prev_fix_enu_m = None;
            self.prev_vel_enu_m_s = None;
            self.prev_q = None;
        }
        // The innovation against the previous fix and velocity.
        let dt_s = self
            .prev_t_us
            .map_or(0.0, |p| now_us.saturating_sub(p) as f64 * 1e-6);
        // Δq per nominal period (×1 exactly when the fixes are nominal).
        let dq_scale = self.prev_t_us.map_or(1.0, |p| {
            let dt_us = now_us.saturating_sub(p);
            if dt_us == 0 || self.cfg.nominal_dt_us == 0 {
                1.0
            } else {
                self.cfg.nominal_dt_us as f64 / dt_us as f64
            }
        });
        let receiver = fix.receiver.filter(|r| r.chi2.is_finite());
        let gnss = GnssDiagnostics {
            chi2: receiver.map_or(0.0, |r| r.chi2),
            sats: receiver.map_or(0, |r| r.sats),
            fix_enu_m: arr3(&fix.pos_enu_m),
            prev_fix_enu_m: self.prev_fix_enu_m.as_ref().map(arr3),
            prev_cmd_vel_enu_m_s: self.prev_vel_enu_m_s.as_ref().map(arr3),
            dt_s,
        };
        let innovation = if dt_s > 0.0 {
            SignalThreshold::innovation_m(&gnss)
        } else {
            None
        };
        self.decision.innovation_m = innovation;
        FixDifferences {
            gnss,
            innovation,
            dq_scale,
        }
    }

    /// Every configured detector on its signal, each latched on its own first
    /// alarm (with its change point when it is BOCPD-type) and reported in the
    /// decision. Returns whether the primary's first alarm is this tick's.
    fn run_detectors(
        &mut self,
        now_us: u64,
        q: f64,
        ins: Option<f64>,
        diff: &FixDifferences,
    ) -> bool {
        let mut primary_fired = false;
        let mut member_latched = false;
        // In `watch` the autopilot flies, not the agent: the critic's q scores a
        // policy that is not the one flying, and bocpd_dq's Δq calibration
        // (fly-mode missions) does not hold there (3 false alarms in 40 nominal
        // hovers, every one bocpd_dq's; `ins` none in 2.2 h: docs/measurements.md,
        // "Hovering"). So in `watch` bocpd_dq counts towards the any-of only on a
        // tick the IMU stream is unusable (none, stale, too slow): it stands in
        // for the inertial reference rather than adding to it. In `fly` both count.
        let dq_counts = self.cfg.mode == Mode::Fly || !self.ins.imu_stream_usable();
        for (i, slot) in self.slots.iter_mut().enumerate() {
            let value = match slot.signal {
                Signal::Q => q,
                Signal::Innovation => diff.innovation.unwrap_or(f64::NAN),
                Signal::DeltaQ => self.prev_q.map_or(f64::NAN, |p| (q - p) * diff.dq_scale),
                Signal::Ins => ins.unwrap_or(f64::NAN),
                Signal::AnyOf => f64::from(u8::from(member_latched)),
            };
            let verdict = slot.detector.update(&Sample {
                value,
                gnss: Some(diff.gnss),
            });
            let first = verdict.alarm && self.slot_first_alarm_us[i].is_none();
            if first {
                self.slot_first_alarm_us[i] = Some(now_us);
                if let Diagnostics::Bocpd { map_run_length, .. } = verdict.diagnostics {
                    let back = map_run_length.saturating_mul(self.cfg.nominal_dt_us);
                    let mut at = now_us.saturating_sub(back);
                    // `ins` dates its own onset: the hinge fitted to the residual
                    // of the shadow that raised it (InsCheck::onset_estimate_us),
                    // where the run length dates the statistic's later shift.
                    if slot.signal == Signal::Ins
                        && self.cfg.ins_onset_fit
                        && let Some(t0) = self.ins.onset_estimate_us()
                    {
                        at = t0.min(now_us);
                    }
                    self.slot_change_point[i] = Some((at, map_run_length));
                }
            }
            if first && i == self.cfg.primary {
                primary_fired = true;
            }
            if crate::monitor::detectors::ANY_OF_MEMBERS.contains(&slot.label) {
                let counts = if slot.signal == Signal::DeltaQ && self.cfg.mode == Mode::Watch {
                    verdict.alarm && dq_counts
                } else {
                    self.slot_first_alarm_us[i].is_some()
                };
                self.slot_counted[i] |= counts;
                member_latched |= self.slot_counted[i];
            }
            self.decision.detectors.push(DetectorReport {
                label: slot.label,
                signal: slot.signal,
                verdict,
                latched: self.slot_first_alarm_us[i].is_some(),
                first_alarm: first,
                first_alarm_us: self.slot_first_alarm_us[i],
            });
        }
        primary_fired
    }

    /// The primary's first alarm latches the monitor for the rest of the
    /// flight and starts the response policy.
    fn latch(&mut self, now_us: u64) {
        self.latched = true;
        self.first_alarm_us = Some(now_us);
        self.decision.first_alarm = true;
        let reason = self
            .decision
            .detectors
            .get(self.cfg.primary)
            .map_or_else(String::new, alarm_reason);
        self.response.on_alarm(&reason, &mut self.decision.actions);
        self.after_response(now_us);
    }
}

/// One fix against the previous tick's ([`Monitor::fix_differences`]).
struct FixDifferences {
    /// The receiver's diagnostics and the kinematic context of the innovation gate.
    gnss: GnssDiagnostics,
    /// |P̂_t − (P̂_{t−1} + dt·ū_{t−1})|, m; None on the first tick after a gap.
    innovation: Option<f64>,
    /// Δq per nominal period: nominal / actual interval.
    dq_scale: f64,
}

/// A short reason for the alarm's STATUSTEXT (≤ 50 bytes with the prefix
/// is not required: the encoder chunks).
fn alarm_reason(r: &DetectorReport) -> String {
    match r.verdict.diagnostics {
        Diagnostics::Bocpd { map_run_length, .. } => {
            format!(
                "{} on {}, run length {map_run_length}",
                r.label,
                r.signal.name()
            )
        }
        Diagnostics::Threshold {
            chi2_alarm,
            innovation_m,
            ..
        } => {
            if chi2_alarm {
                format!("{} chi2", r.label)
            } else {
                format!(
                    "{} innovation {:.1} m",
                    r.label,
                    innovation_m.unwrap_or(0.0)
                )
            }
        }
        _ => format!("{} on {}", r.label, r.signal.name()),
    }
}
