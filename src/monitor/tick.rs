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
//! 2. Φ_t (paper eq 9) with [`build_state`] from that position, the ADS-B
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
//! The `extnav` fallback (issue 14): when the response starts an `extnav` step the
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

use driftguard_sitl::flow::{self, FlowInputs};
use driftguard_sitl::scenario::Scenario;
use nalgebra::Vector3;

use super::decision::{Decision, DetectorReport, TickStatus};
use super::detectors::{DetectorSlot, Signal};
use super::inputs::{NavSource, ObstacleInput, TickInputs};
use super::response::{Policy, Response, ResponseAction};
use crate::agent::{Policy as AgentPolicy, StateScale, build_state, flow_params};
use crate::detect::threshold::SignalThreshold;
use crate::detect::{Diagnostics, GnssDiagnostics, Sample};
use crate::link::vocab::{Command, Outcome};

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

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn arr3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// Errors building a [`Monitor`].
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
    pub ins: super::ins::InsConfig,
    /// The `ins` check's navigation filter settings.
    pub nav: crate::nav::NavConfig,
    /// How far before the detectors' change point the `extnav` rollback goes, µs.
    /// Default [`DEFAULT_ROLLBACK_MARGIN_US`].
    pub rollback_margin_us: u64,
    /// `ins`'s change point from the hinge fitted to its shadow's residual
    /// ([`super::ins::InsCheck::onset_estimate_us`]) rather than from its BOCPD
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
/// seeds of the drift (`eval::episode::measure::extnav_design`) the goal rate was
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
/// few missions the estimate could still finish: on 100 calibration seeds 73 % reached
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
            ins: super::ins::InsConfig::default(),
            nav: crate::nav::NavConfig::default(),
            rollback_margin_us: DEFAULT_ROLLBACK_MARGIN_US,
            ins_onset_fit: true,
            extnav_max_pos_sigma_m: DEFAULT_EXTNAV_SIGMA_FACTOR * scenario.success_radius_m,
        }
    }

    fn validate(&self) -> Result<(), TickError> {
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
    /// IMU and baro samples since the last tick (issue 13).
    samples: super::ins::SampleBuffer,
    /// The `ins` check: the aided filter and its unaided shadows.
    ins: super::ins::InsCheck,
    /// Per detector: its change-point estimate at its first alarm (time, µs, and
    /// the MAP run length, ticks), for BOCPD-type detectors.
    slot_change_point: Vec<Option<(u64, u64)>>,
    /// The rollback, once done (issue 14).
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

    /// Whether the `ins` check runs (issue 13). The daemon reports each change once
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

    /// Time of the latching alarm, µs.
    pub fn first_alarm_us(&self) -> Option<u64> {
        self.first_alarm_us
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
        first_alarm_us: u64,
        response: super::response::ResponseState,
    ) -> Option<Command> {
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

    /// One tick at `now_us` with `inputs`.
    pub fn tick(&mut self, now_us: u64, inputs: &TickInputs) -> &Decision {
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

    fn compute(&mut self, now_us: u64, inputs: &TickInputs) -> TickStatus {
        if self.last_t_us.is_some_and(|p| now_us < p) {
            return TickStatus::TimeBackwards;
        }
        self.last_t_us = Some(now_us);
        // The inertial check runs on every tick in time order (it must consume the
        // samples), before the fix is applied, and applies it only until the latch.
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
            super::ins::InsStatus::Available if ready => "",
            super::ins::InsStatus::Available => "companion filter not started",
            super::ins::InsStatus::Unavailable(r) => r,
        };
        // An extnav step already running keeps its filter; availability matters
        // only for a step that has yet to start.
        self.response.set_extnav_available(ready, reason);
        if self.rollback.is_some() && self.response.navigate_on_companion() {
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
        let Some(fix) = inputs.fix else {
            return TickStatus::NoFix;
        };
        if !finite3(&fix.pos_enu_m) {
            return TickStatus::NonFiniteFix;
        }
        let estimator = inputs
            .estimator
            .filter(|e| finite3(&e.pos_enu_m) && finite3(&e.vel_enu_m_s));
        let nav_pos = match self.decision.nav {
            NavSource::Gnss => fix.pos_enu_m,
            NavSource::Estimator => match estimator {
                Some(e) => e.pos_enu_m,
                None => return TickStatus::NoEstimator,
            },
            NavSource::Companion => match &self.decision.extnav {
                Some(e) => Vector3::from(e.pos_enu_m),
                None => return TickStatus::NoEstimator,
            },
        };
        let goal = self.cfg.goal_enu_m;
        let obstacle = match inputs.obstacle {
            Some(o) => o,
            None => {
                self.decision.virtual_obstacle = true;
                let back = nav_pos - goal;
                let n = back.norm();
                let dir = if n > 1e-9 && n.is_finite() {
                    back / n
                } else {
                    Vector3::new(-1.0, 0.0, 0.0)
                };
                ObstacleInput {
                    pos_enu_m: nav_pos
                        + dir
                            * (self.cfg.virtual_obstacle_range_m
                                + self.cfg.virtual_obstacle_radius_m),
                    vel_enu_m_s: Vector3::zeros(),
                    radius_m: self.cfg.virtual_obstacle_radius_m,
                }
            }
        };
        let phi = build_state(
            &nav_pos,
            &obstacle.pos_enu_m,
            &obstacle.vel_enu_m_s,
            obstacle.radius_m,
            &goal,
            &self.cfg.state_scale,
        );
        if !phi.iter().all(|x| x.is_finite()) {
            return TickStatus::NonFiniteState;
        }
        self.decision.phi = Some(phi);
        let Ok((a, q)) = self.policy.act_and_q(&phi) else {
            return TickStatus::NonFiniteQ;
        };
        if !(q.is_finite() && a.iter().all(|x| x.is_finite())) {
            return TickStatus::NonFiniteQ;
        }
        let q = f64::from(q);
        self.decision.action = Some(a);
        self.decision.q = Some(q);
        let v = flow::velocity(
            &FlowInputs {
                pos_enu_m: nav_pos,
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
        let g = GnssDiagnostics {
            chi2: receiver.map_or(0.0, |r| r.chi2),
            sats: receiver.map_or(0, |r| r.sats),
            fix_enu_m: arr3(&fix.pos_enu_m),
            prev_fix_enu_m: self.prev_fix_enu_m.as_ref().map(arr3),
            prev_cmd_vel_enu_m_s: self.prev_vel_enu_m_s.as_ref().map(arr3),
            dt_s,
        };
        let innovation = if dt_s > 0.0 {
            SignalThreshold::innovation_m(&g)
        } else {
            None
        };
        self.decision.innovation_m = innovation;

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
                Signal::Innovation => innovation.unwrap_or(f64::NAN),
                Signal::DeltaQ => self.prev_q.map_or(f64::NAN, |p| (q - p) * dq_scale),
                Signal::Ins => ins.unwrap_or(f64::NAN),
                Signal::AnyOf => f64::from(u8::from(member_latched)),
            };
            let verdict = slot.detector.update(&Sample {
                value,
                gnss: Some(g),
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
            if super::detectors::ANY_OF_MEMBERS.contains(&slot.label) {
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
        if primary_fired && !self.latched {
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

        self.prev_t_us = Some(now_us);
        self.prev_q = Some(q);
        self.prev_fix_enu_m = Some(fix.pos_enu_m);
        self.prev_vel_enu_m_s = setpoint.or(estimator.map(|e| e.vel_enu_m_s));
        TickStatus::Ok
    }
}

impl Monitor {
    /// After the response machine acted: an `extnav` step that just started gets
    /// its rollback (once); if the filter cannot roll back the step fails and the
    /// chain escalates.
    fn after_response(&mut self, now_us: u64) {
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
                let rec = super::decision::RollbackRecord {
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
                    && super::detectors::ANY_OF_MEMBERS.contains(&slot.label)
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
