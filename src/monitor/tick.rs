//! The pure tick: one GNSS fix in, one decision out (pure: no I/O, no clock).
//!
//! [`Monitor::tick`]`(now_us, &TickInputs) -> &Decision` is synchronous, does
//! no I/O and reads no clock: time is the argument. The daemon (tokio),
//! `replay` (a tlog) and `eval` (the in-process world) all call it, and all
//! build its inputs with the ONE conversion [`super::InputConverter::convert`] from
//! the link's typed telemetry ([`crate::link::vocab`], decoded by `crate::link::telemetry`); the in-process
//! world first becomes the same telemetry values with
//! [`crate::eval::observe::telemetry_from_observation`] (quantised as MAVLink carries them), so
//! the in-process and the UDP paths share every step after the wire.
//!
//! One tick:
//! 1. the navigation position: the GNSS fix, or — once the response has
//!    started an `ekf-source` step — the estimator's position, or — once it has
//!    started an `extnav` step — the companion filter's own rolled-back,
//!    unaided estimate (never GNSS again until [`Monitor::resume_gnss`]);
//! 2. Φ_t (paper eq 9) with [`crate::agent::build_state`] from that position, the ADS-B
//!    obstacle (or the virtual obstacle, below) and the goal;
//! 3. a_t = μ(Φ_t) (actor), the flow-field velocity for a_t (the IFDS of `sitl/src/flow.rs`,
//!    eq 8's input) — the setpoint in `fly` mode, only proposed in `watch`;
//! 4. q_t = Q(Φ_t, a_t) (critic);
//! 5. every configured detector on its signal (q_t, its increment
//!    Δq_t = q_t − q_{t−1}, or the position innovation
//!    |P̂_t − (P̂_{t−1} + dt·ū_{t−1})|), with the receiver's χ²
//!    when the inputs carry it;
//! 6. the latch: the primary detector's first alarm latches the monitor's
//!    alarm for the rest of the flight (a detection triggers a fallback; it
//!    is never un-triggered), and starts the response policy
//!    ([`super::response`]); each detector is also latched on its own first
//!    alarm for the evaluation's metrics.
//!
//! The `extnav` fallback: when the response starts an `extnav` step the
//! monitor rolls its filter back to the change point the latching detectors
//! estimate — for each (the primary and, for the any-of, its members) that
//! carries a BOCPD MAP run length l̂ at its first alarm, t_alarm − l̂ · nominal
//! tick; the earliest of them — minus [`TickConfig::rollback_margin_us`], logs it
//! once ([`Decision::rollback`]) and from then on fills [`Decision::extnav`] each
//! tick (even without a fix). When the filter's horizontal 1σ passes
//! [`TickConfig::extnav_max_pos_sigma_m`] the response jumps to its next `mode:`
//! step ([`Response::escalate_on_uncertainty`]).
//!
//! Degraded ticks: no 3-D fix, a non-finite fix / estimator / Φ / q, time
//! going backwards, or navigation on the estimator with no estimator yet —
//! the tick is skipped and flagged ([`TickStatus`]), no detector sees it,
//! no setpoint is emitted; NaN never reaches a detector.
//!
//! Receiver diagnostics (χ², satellites used) exist in-process and when the
//! SITL publishes them; GPS_RAW_INT from a real autopilot has neither, so
//! the signal-threshold detector then runs its innovation gate only (its χ²
//! test needs N > 4 satellites with a χ²; we pass N = 0).
//!
//! No obstacle (real logs carry no ADS-B): a VIRTUAL obstacle, stationary,
//! of the protection radius, parked [`TickConfig::virtual_obstacle_range_m`]
//! (default 100 m) straight behind the vehicle (away from the goal). This
//! keeps Φ's surface block in the range the agent saw in training after the
//! real obstacle had passed (a far-away parked sphere would push it far
//! out of range), and the flow field's modulation is ≈ identity.
//!
//! Decision log: [`Decision::write_json`] prints one JSON line with a fixed
//! field order; floats are printed by `serde_json` (ryu: the shortest string
//! that round-trips), so the same inputs give the same bytes.
//!
//! Files: this one (the [`Monitor`] and its public calls), `tick/config.rs`
//! ([`TickConfig`], [`Mode`], [`TickError`]), `tick/steps.rs` (the steps of one
//! tick), `tick/rollback.rs` (the `extnav` step's rollback).

mod config;
mod rollback;
mod steps;

pub use config::{
    DEFAULT_EXTNAV_SIGMA_FACTOR, DEFAULT_GAP_US, DEFAULT_ROLLBACK_MARGIN_US, Mode, TickConfig,
    TickError,
};

use super::decision::{Decision, TickStatus};
use super::detectors::DetectorSlot;
use super::inputs::{NavSource, TickInputs};
use super::response::{Policy, Response, ResponseAction};
use crate::agent::Policy as AgentPolicy;
use crate::link::vocab::{Command, Outcome};
use crate::time::VehicleUs;
use nalgebra::Vector3;

/// The monitor: the agent's networks, the detectors, the latch and the
/// response machine, plus the little state the next tick needs.
#[derive(Debug)]
pub struct Monitor {
    cfg: TickConfig,
    policy: AgentPolicy,
    slots: Vec<DetectorSlot>,
    response: Response,
    latched: bool,
    first_alarm_us: Option<u64>,
    slot_first_alarm_us: Vec<Option<u64>>,
    /// Per detector: it has counted towards the latched any-of (a member that
    /// alarmed; in `watch` mode `bocpd_dq` only while the IMU stream is unusable).
    slot_counted: Vec<bool>,
    /// Time of the last tick that was not going backwards.
    last_t_us: Option<u64>,
    /// Time of the last processed fix (the innovation's dt).
    prev_t_us: Option<u64>,
    prev_fix_enu_m: Option<Vector3<f64>>,
    prev_vel_enu_m_s: Option<Vector3<f64>>,
    prev_q: Option<f64>,
    ticks: u64,
    decision: Decision,
    /// IMU and baro samples since the last tick.
    samples: super::ins::SampleBuffer,
    /// The `ins` check: the aided filter and its unaided shadows.
    ins: super::ins::InsCheck,
    /// Per detector: its change-point estimate at its first alarm (time, µs, and
    /// the MAP run length, ticks), for BOCPD-type detectors.
    slot_change_point: Vec<Option<(u64, u64)>>,
    /// The rollback, once done.
    rollback: Option<super::decision::RollbackRecord>,
    /// GNSS re-admitted into the companion filter by [`Monitor::resume_gnss`].
    gnss_resumed: bool,
}

impl Monitor {
    /// A monitor with these networks, detectors and response policy.
    ///
    /// # Errors
    /// [`TickError`] for no detectors, a primary index out of range or an
    /// invalid configuration value.
    pub fn new(
        cfg: TickConfig,
        policy: AgentPolicy,
        detectors: Vec<DetectorSlot>,
        response: Policy,
    ) -> Result<Self, TickError> {
        cfg.validate()?;
        if detectors.is_empty() {
            return Err(TickError::NoDetectors);
        }
        if cfg.primary >= detectors.len() {
            return Err(TickError::PrimaryOutOfRange {
                index: cfg.primary,
                count: detectors.len(),
            });
        }
        let n = detectors.len();
        let mut decision = Decision::empty();
        decision.detectors.reserve(n);
        decision.actions.reserve(4);
        Ok(Self {
            cfg,
            policy,
            slots: detectors,
            response: Response::new(response),
            latched: false,
            first_alarm_us: None,
            slot_first_alarm_us: vec![None; n],
            slot_counted: vec![false; n],
            last_t_us: None,
            prev_t_us: None,
            prev_fix_enu_m: None,
            prev_vel_enu_m_s: None,
            prev_q: None,
            ticks: 0,
            decision,
            samples: super::ins::SampleBuffer::default(),
            ins: super::ins::InsCheck::new(cfg.ins, cfg.nav).map_err(|_| {
                TickError::InvalidConfig {
                    name: "nav",
                    value: f64::NAN,
                    requirement: "a valid navigation config",
                }
            })?,
            slot_change_point: vec![None; n],
            rollback: None,
            gnss_resumed: false,
        })
    }

    /// An IMU sample (specific force, body FRD, with the autopilot's attitude) that
    /// arrived since the last fix; the next tick consumes it. Bounded (see
    /// [`super::ins::SampleBuffer`]).
    pub fn push_imu(&mut self, sample: crate::nav::ImuSample) {
        self.samples.push_imu(sample);
    }

    /// A barometer sample that arrived since the last fix; the next tick consumes it.
    pub fn push_baro(&mut self, sample: crate::nav::BaroSample) {
        self.samples.push_baro(sample);
    }

    /// Whether the `ins` check runs. The daemon reports each change once
    /// (decision log and STATUSTEXT).
    pub fn ins_status(&self) -> super::ins::InsStatus {
        self.ins.status()
    }

    /// The `ins` check (its filter, statistic and status).
    pub fn ins(&self) -> &super::ins::InsCheck {
        &self.ins
    }

    /// The configuration.
    pub fn config(&self) -> &TickConfig {
        &self.cfg
    }

    /// The detector labels, in order.
    pub fn labels(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.slots.iter().map(|s| s.label)
    }

    /// Has the alarm latched?
    pub fn latched(&self) -> bool {
        self.latched
    }

    /// Time of the latching alarm (the tick's time).
    pub fn first_alarm_us(&self) -> Option<VehicleUs> {
        self.first_alarm_us.map(VehicleUs::from_us)
    }

    /// The response machine.
    pub fn response(&self) -> &Response {
        &self.response
    }

    /// The rollback the `extnav` step did, if it ran.
    pub fn rollback(&self) -> Option<&super::decision::RollbackRecord> {
        self.rollback.as_ref()
    }

    /// Re-admit GNSS into the companion filter after an `extnav` rollback: the
    /// only way it comes back (no timeout, no covariance inflation; the daemon
    /// calls it on the operator's command, `daemon::core`'s "Operator command"). From the next tick the fixes are applied
    /// again and the bias is released; the tick keeps navigating on the companion
    /// filter (now aided) and keeps filling [`Decision::extnav`] while the
    /// autopilot is on source set 2 — switching it back to set 1 is the operator's
    /// own command. Does nothing before a rollback.
    pub fn resume_gnss(&mut self) {
        if self.rollback.is_some() {
            self.gnss_resumed = true;
            self.ins.resume_gnss();
        }
    }

    /// The position the next tick navigates on.
    pub fn nav_source(&self) -> NavSource {
        if self.response.navigate_on_companion() {
            NavSource::Companion
        } else if self.response.navigate_on_estimator() {
            NavSource::Estimator
        } else {
            NavSource::Gnss
        }
    }

    /// The last decision.
    pub fn decision(&self) -> &Decision {
        &self.decision
    }

    /// Back to the freshly built state (a new flight): detectors reset,
    /// latch cleared, response idle.
    pub fn reset(&mut self) {
        for s in &mut self.slots {
            s.detector.reset();
        }
        self.response.reset();
        self.latched = false;
        self.first_alarm_us = None;
        self.slot_first_alarm_us.iter_mut().for_each(|t| *t = None);
        self.slot_counted.iter_mut().for_each(|c| *c = false);
        self.last_t_us = None;
        self.prev_t_us = None;
        self.prev_fix_enu_m = None;
        self.prev_vel_enu_m_s = None;
        self.prev_q = None;
        self.ticks = 0;
        self.decision = Decision::empty();
        self.samples.clear();
        self.ins.reset();
        self.slot_change_point.iter_mut().for_each(|t| *t = None);
        self.rollback = None;
        self.gnss_resumed = false;
    }

    /// Start latched, as a monitor restarted after its alarm latched (the state a
    /// previous process persisted): the latch and the primary detector's first
    /// alarm are set to `first_alarm_us`, and the response machine is walked, with
    /// its own transitions, to `response` (steps before a `Waiting`/`Done` index
    /// count as not accepted; `Done` accepts its step; `Exhausted` fails every
    /// step; `Idle`, or an index the policy does not have, starts the chain from
    /// its first step). No detector is reset or re-armed: a later alarm cannot
    /// latch again. Returns the command to send again when the machine ends
    /// waiting for one (its outcome was lost with the previous process).
    pub fn restore_latched(
        &mut self,
        first_alarm: VehicleUs,
        response: super::response::ResponseState,
    ) -> Option<Command> {
        let first_alarm_us = first_alarm.as_us();
        use super::response::ResponseState as S;
        let mut scratch = Vec::new();
        self.latched = true;
        self.first_alarm_us = Some(first_alarm_us);
        if let Some(t) = self.slot_first_alarm_us.get_mut(self.cfg.primary) {
            t.get_or_insert(first_alarm_us);
        }
        self.response.reset();
        self.response.on_alarm("restored", &mut scratch);
        let steps = self.response.policy().steps().len();
        let (target, accept) = match response {
            S::Idle => (0, false),
            S::Waiting { index } => (index, false),
            S::Done { index } => (index, true),
            S::Exhausted => (steps, false),
        };
        let target = if target > steps { 0 } else { target };
        while let S::Waiting { index } = self.response.state() {
            let Some(cmd) = self
                .response
                .policy()
                .steps()
                .get(index)
                .and_then(|s| s.command())
            else {
                break;
            };
            if index < target {
                self.response
                    .on_outcome(&cmd, Outcome::Denied, &mut scratch);
            } else if accept {
                self.response
                    .on_outcome(&cmd, Outcome::Accepted, &mut scratch);
            } else {
                break;
            }
        }
        self.decision.alarm = true;
        self.decision.response = self.response.state();
        match self.response.state() {
            S::Waiting { index } => self
                .response
                .policy()
                .steps()
                .get(index)
                .and_then(|s| s.command()),
            _ => None,
        }
    }

    /// Feed back the command protocol's outcome for `command` (from the
    /// shell's [`crate::link::command::CommandTracker`]). Returns what the
    /// shell must do next (escalation), also kept in
    /// [`Monitor::decision`]`().actions` until the next tick.
    pub fn on_command_outcome(&mut self, command: &Command, outcome: Outcome) -> &[ResponseAction] {
        self.decision.actions.clear();
        self.decision.rollback = None;
        self.response
            .on_outcome(command, outcome, &mut self.decision.actions);
        let t = self.decision.t_us;
        self.after_response(t);
        self.decision.response = self.response.state();
        &self.decision.actions
    }

    /// One tick at `t` (the fix's vehicle time) with `inputs`.
    pub fn tick(&mut self, t: VehicleUs, inputs: &TickInputs) -> &Decision {
        let now_us = t.as_us();
        let nav = self.nav_source();
        let d = &mut self.decision;
        d.t_us = now_us;
        d.tick = self.ticks;
        self.ticks += 1;
        d.status = TickStatus::Ok;
        d.nav = nav;
        d.virtual_obstacle = false;
        d.phi = None;
        d.action = None;
        d.velocity_enu_m_s = None;
        d.setpoint_enu_m_s = None;
        d.q = None;
        d.innovation_m = None;
        d.ins_statistic = None;
        d.extnav = None;
        d.rollback = None;
        d.detectors.clear();
        d.first_alarm = false;
        d.actions.clear();
        d.alarm = self.latched;
        d.response = self.response.state();

        let status = self.compute(now_us, inputs);
        let d = &mut self.decision;
        d.status = status;
        if status != TickStatus::Ok && status != TickStatus::TimeBackwards {
            // No fix context for the next innovation.
            self.prev_fix_enu_m = None;
        }
        d.alarm = self.latched;
        d.response = self.response.state();
        &self.decision
    }
}
