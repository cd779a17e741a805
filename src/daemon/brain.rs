//! The real [`Brain`]: the pure tick ([`crate::monitor::Monitor`]) with the model and
//! detectors loaded for a monitor configuration, fed through the one telemetry
//! conversion ([`crate::monitor::InputConverter`]).

use std::path::PathBuf;
use std::sync::Arc;

use thiserror::Error;

use super::core::{Brain, BrainOutput};
use super::state::{PersistedAlarm, StateStore};
use crate::link::command::Completion;
use crate::link::vocab::{GpsRaw, SpoofingState, Telemetry};
use crate::monitor::decision_log::LineWanted;
use crate::monitor::watchdog::LinkState;
use crate::monitor::{Decision, DetectorOverrides, Mode, Policy, TickInputs};
use crate::time::{MonitorUs, VehicleUs};

/// Why the monitor's brain could not be built (one line each).
#[derive(Debug, Error)]
pub enum BrainError {
    /// The model cannot be loaded.
    #[error("model: {0}")]
    Model(#[from] crate::agent::model::ModelError),
    /// The model carries no nominal calibration (μ0, σ0 of q).
    #[error("model {0}: no calibration (μ0, σ0) in model.json: run `driftguard train` to the end")]
    NoCalibration(String),
    /// A detector parameter is invalid.
    #[error("detector: {0}")]
    Detector(#[from] crate::detect::DetectError),
    /// The tick refused its configuration.
    #[error("tick: {0}")]
    Tick(#[from] crate::monitor::TickError),
    /// `detector.primary` names no detector of this model.
    #[error("detector.primary: no detector {0:?} for this model")]
    NoPrimary(String),
    /// The primary needs the model's detector calibration, which it lacks (a
    /// retrained model not yet calibrated): never a silent fallback to a detector
    /// that does not alarm.
    #[error(
        "model {model}: the primary detector {detector} needs the model's detector calibration (the `detectors` table of model.json), which it lacks: run `driftguard calibrate --model {model}` (or choose another with [detector] primary)"
    )]
    Uncalibrated {
        /// The model directory.
        model: String,
        /// The primary detector.
        detector: String,
    },
    /// The default scenario (goal, cruise speed, limits) cannot be loaded.
    #[error("scenario: {0}")]
    Scenario(String),
}

/// The real brain: the pure tick ([`crate::monitor::Monitor`]) fed through the one
/// telemetry conversion ([`crate::monitor::InputConverter`]).
///
/// - Detectors: [`crate::monitor::monitor_specs`] (the one factory; `bocpd_dq` from
///   the model's `detectors` table, `ins` and the latched any-of `bocpd_dq|ins` when
///   the table has its `ins` entry, whose GNSS R the `ins` check's aided filter
///   takes); the latching (primary) one is `detector.primary`, by default
///   `bocpd_dq|ins` (the paper's BOCPD on q never alarms with the shipped model, see
///   the README's results section), `bocpd_dq` with a note in the log and the start
///   record when the table has no `ins`. A model without the table cannot build
///   `bocpd_dq`: [`BrainError::Uncalibrated`].
/// - Home (the local origin) is the first HOME_POSITION; fixes before it are counted
///   and not ticked ([`TickBrain::fixes_before_home`]).
/// - The latest GLOBAL_POSITION_INT and ADSB_VEHICLE are the estimator and obstacle
///   inputs (one obstacle: the latest track heard; no ADS-B at all → the tick's
///   virtual obstacle, see `monitor::tick`).
/// - The tick's time is GPS_RAW_INT.time_usec (the vehicle's clock), or the record
///   time when the autopilot leaves it 0.
/// - Receiver diagnostics (χ², satellites) are not read from the link: a real
///   autopilot does not publish them, so the `threshold` detector runs its
///   innovation gate only.
/// - Each tick sends NAMED_VALUE_FLOAT `q`, `map_rl` (BOCPD's MAP run length), `ins`
///   (the inertial check's statistic, only while it is available and finite) and
///   `tick` (the tick number; the lockstep SITL's tick message in `rehearse`), last.
/// - IMU, ATTITUDE and SCALED_PRESSURE samples are paired and put on the tick's time
///   base by [`super::inertial`] and pushed into the monitor just before each fix's
///   tick. After each tick, a change of [`crate::monitor::Monitor::ins_status`] (the
///   first tick counts as one) is said once: an `ins_unavailable {t_us, reason}` /
///   `ins_available {t_us}` decision-log event and one STATUSTEXT.
/// - [`Brain::resume_gnss`] (the operator's command, see [`super::core`]) calls
///   [`crate::monitor::Monitor::resume_gnss`] once the `extnav` step has rolled
///   back; before that there is nothing to resume. Not persisted: a restarted
///   monitor has no rollback to resume.
pub struct TickBrain {
    monitor: crate::monitor::Monitor,
    protection_radius_m: f64,
    converter: Option<crate::monitor::InputConverter>,
    last_global: Option<crate::link::vocab::GlobalPosition>,
    last_adsb: Option<crate::link::vocab::AdsbVehicle>,
    last_sim: Option<crate::link::vocab::SimState>,
    alarm_deviation_m: Option<f64>,
    line: Vec<u8>,
    ticks: u64,
    fixes_before_home: u64,
    home_from_first_fix: bool,
    description: String,
    /// Where the latched alarm and the response state are persisted (none: not kept).
    state: Option<Arc<StateStore>>,
    /// What was last persisted (or restored).
    persisted: Option<PersistedAlarm>,
    /// Restored from a previous process: the STATUSTEXT and the command to resend,
    /// emitted once the vehicle is connected.
    restored: Option<(String, Option<crate::link::vocab::Command>)>,
    connected: bool,
    inertial: super::inertial::InertialPairing,
    /// The `ins` availability last reported.
    ins_report: super::inertial::InsReport,
}

impl std::fmt::Debug for TickBrain {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TickBrain")
            .field("description", &self.description)
            .field("ticks", &self.ticks)
            .finish_non_exhaustive()
    }
}

/// What the brain is built from (the CLI maps its validated config onto this).
#[derive(Debug, Clone, PartialEq)]
pub struct BrainConfig {
    /// Fly or watch.
    pub mode: Mode,
    /// Model directory; `None` = the shipped model.
    pub model_dir: Option<PathBuf>,
    /// Goal, ENU metres about home; `None` = the default scenario's goal.
    pub goal_enu_m: Option<[f64; 3]>,
    /// Protection radius around an ADS-B track (m).
    pub obstacle_radius_m: f64,
    /// Detector overrides (primary, the paper's BOCPD settings).
    pub detector: DetectorOverrides,
    /// The response policy, escalation order.
    pub response: Policy,
    /// The vehicle profile the `ins` check runs with; `None` = the model's own
    /// table (the simulator's sensors: what `rehearse` and `eval` fly).
    pub profile: Option<crate::monitor::VehicleProfile>,
}

impl TickBrain {
    /// The brain for `cfg`: the model (shipped or `model_dir`), the default
    /// scenario's goal, cruise speed and limits (goal overridden by `goal_enu_m`), the
    /// standard detectors with the paper's BOCPD (overridden by `detector`), the
    /// response policy.
    ///
    /// # Errors
    /// [`BrainError`] naming what could not be built.
    pub fn from_config(cfg: &BrainConfig) -> Result<Self, BrainError> {
        use crate::monitor::{
            FactoryError, TickConfig, build_all, ins_config, monitor_specs, primary_index,
            primary_note,
        };
        let (model, model_name) = match &cfg.model_dir {
            Some(dir) => (
                crate::agent::model::Model::load(dir)?,
                dir.display().to_string(),
            ),
            None => (crate::agent::model::Model::shipped()?, "shipped".to_owned()),
        };
        let cal = model
            .meta
            .calibration
            .ok_or_else(|| BrainError::NoCalibration(model_name.clone()))?;
        let scenario = driftguard_sitl::scenario::Scenario::paper()
            .map_err(|e| BrainError::Scenario(e.to_string()))?;
        let mut tick_cfg = TickConfig::from_scenario(&scenario, model.meta.state_scale, cfg.mode);
        if let Some(g) = cfg.goal_enu_m {
            tick_cfg.goal_enu_m = nalgebra::Vector3::new(g[0], g[1], g[2]);
        }
        // A vehicle profile replaces the table's `ins` entry (its detector, R
        // and shadows) and brings its own noise model.
        let table = match (&cfg.profile, model.meta.detectors.as_ref()) {
            (Some(p), Some(t)) => Some(crate::agent::model::DetectorCalibration {
                ins: Some(p.ins),
                ..t.clone()
            }),
            (_, t) => t.cloned(),
        };
        let specs = monitor_specs(cal, table.as_ref(), &cfg.detector);
        // The `ins` check's aided filter with the GNSS R it was calibrated with.
        tick_cfg.ins = ins_config(table.as_ref());
        if let Some(p) = &cfg.profile {
            tick_cfg.ins = p.ins_config();
            tick_cfg.nav = p.nav_config(tick_cfg.nav);
        }
        let note = primary_note(&specs, &cfg.detector);
        if let Some(n) = &note {
            tracing::info!("{n}");
        }
        tick_cfg.primary = primary_index(&specs, &cfg.detector).map_err(|e| match e {
            FactoryError::Uncalibrated { detector } => BrainError::Uncalibrated {
                model: model_name.clone(),
                detector,
            },
            FactoryError::UnknownPrimary { primary, .. } => BrainError::NoPrimary(primary),
        })?;
        let detectors = build_all(&specs)?;
        let labels: Vec<&str> = detectors.iter().map(|s| s.label).collect();
        let mut description = format!(
            "model {model_name} (hidden {}, mu0 {:.4}, sigma0 {:.4}); detectors {}; primary {}",
            model.meta.hidden,
            cal.mu0,
            cal.sigma0,
            labels.join(","),
            labels.get(tick_cfg.primary).copied().unwrap_or("?"),
        );
        if labels.contains(&"ins") {
            description.push_str(&format!(
                "; ins gnss_r {} m / {} m",
                tick_cfg.ins.aiding_sigma_h_m, tick_cfg.ins.aiding_sigma_v_m
            ));
            if let Some(p) = &cfg.profile {
                description.push_str(&format!("; vehicle profile {}", p.name));
            }
        }
        if cfg.mode == crate::monitor::Mode::Watch
            && labels.get(tick_cfg.primary) == Some(&crate::monitor::DEFAULT_PRIMARY)
        {
            description.push_str("; watch: bocpd_dq counts only while the IMU stream is unusable");
        }
        if let Some(n) = note {
            description.push_str(&format!(" ({n})"));
        }
        let monitor = crate::monitor::Monitor::new(
            tick_cfg,
            model.policy(),
            detectors,
            cfg.response.clone(),
        )?;
        Ok(Self {
            monitor,
            protection_radius_m: cfg.obstacle_radius_m,
            converter: None,
            last_global: None,
            last_adsb: None,
            last_sim: None,
            alarm_deviation_m: None,
            line: Vec::with_capacity(1024),
            ticks: 0,
            fixes_before_home: 0,
            home_from_first_fix: false,
            description,
            state: None,
            persisted: None,
            restored: None,
            connected: false,
            inertial: super::inertial::InertialPairing::default(),
            ins_report: super::inertial::InsReport::default(),
        })
    }

    /// Persist the latched alarm and the response state into `store` whenever they
    /// change (written and synced at the alarm, before its decision line is logged).
    #[must_use]
    pub fn with_state_store(mut self, store: Arc<StateStore>) -> Self {
        self.state = Some(store);
        self
    }

    /// Start latched with the alarm a previous process persisted
    /// ([`crate::monitor::Monitor::restore_latched`]): GNSS_INTEGRITY reports
    /// DETECTED from the start, no later alarm re-latches, and once the vehicle is
    /// connected one STATUSTEXT says so and a response command that was waiting for
    /// its ack is sent again. A response state saved under another policy restarts
    /// the configured policy from its first step. Returns the restored response
    /// state's name.
    pub fn restore(&mut self, alarm: &PersistedAlarm) -> &'static str {
        let policy = self.monitor.response().policy().spec();
        let same_policy = alarm.policy == policy
            || crate::monitor::Policy::parse(&alarm.policy).is_ok_and(|p| p.spec() == policy);
        let state = if same_policy {
            alarm
                .response_state()
                .unwrap_or(crate::monitor::ResponseState::Idle)
        } else {
            tracing::warn!(saved = %alarm.policy, configured = %policy, "restored alarm: the response policy changed; starting it from its first step");
            crate::monitor::ResponseState::Idle
        };
        let resend = self.monitor.restore_latched(alarm.first_alarm_us, state);
        let restored = self.monitor.response().state();
        let text = format!(
            "driftguard: alarm restored after restart (latched at {} s), response {}",
            alarm.first_alarm_us.as_us() / 1_000_000,
            restored.name()
        );
        tracing::warn!(
            first_alarm_us = alarm.first_alarm_us.as_us(),
            response = restored.name(),
            "latched alarm restored from the state file"
        );
        self.restored = Some((text, resend));
        self.persisted = Some(PersistedAlarm::new(alarm.first_alarm_us, restored, &policy));
        self.persist();
        restored.name()
    }

    /// Write the alarm state if it changed since the last write.
    fn persist(&mut self) {
        let Some(store) = &self.state else {
            return;
        };
        let now = self.monitor.first_alarm_us().map(|t| {
            PersistedAlarm::new(
                t,
                self.monitor.response().state(),
                &self.monitor.response().policy().spec(),
            )
        });
        // Only an operator clears an alarm (`--clear-alarm`): never written as absent.
        if now.is_none() || now == self.persisted {
            return;
        }
        match store.set_alarm(now.clone()) {
            Ok(()) => self.persisted = now,
            Err(e) => tracing::error!(%e, "the latched alarm could not be persisted"),
        }
    }

    /// The tick.
    #[must_use]
    pub fn monitor(&self) -> &crate::monitor::Monitor {
        &self.monitor
    }

    /// Simulators only (SIM_STATE): the true deviation at the first alarm, |true
    /// position − GNSS fix| in metres (the latest SIM_STATE before the alarm's fix).
    #[must_use]
    pub fn alarm_deviation_m(&self) -> Option<f64> {
        self.alarm_deviation_m
    }

    /// Take the first 3-D fix as home when no HOME_POSITION came before it (replay of
    /// logs that hold none; a live monitor waits for HOME_POSITION, which it requests).
    #[must_use]
    pub fn with_home_from_first_fix(mut self, yes: bool) -> Self {
        self.home_from_first_fix = yes;
        self
    }

    /// GNSS fixes received before HOME_POSITION (not ticked).
    #[must_use]
    pub fn fixes_before_home(&self) -> u64 {
        self.fixes_before_home
    }

    /// The IMU/baro pairing counts (samples pushed, dropped, …).
    #[must_use]
    pub fn inertial_stats(&self) -> super::inertial::InertialStats {
        self.inertial.stats()
    }

    fn actions(actions: &[crate::monitor::ResponseAction], out: &mut BrainOutput) {
        for a in actions {
            match a {
                crate::monitor::ResponseAction::Submit(c) => out.commands.push(*c),
                crate::monitor::ResponseAction::StatusText { severity, text } => {
                    out.texts.push((*severity, text.clone()));
                }
                crate::monitor::ResponseAction::NavigateOnEstimator
                | crate::monitor::ResponseAction::NavigateOnCompanion => {}
            }
        }
    }

    /// Once the vehicle is connected after a restart with a restored alarm: its
    /// STATUSTEXT and the response command to send again.
    fn say_restored(&mut self, out: &mut BrainOutput) {
        if self.connected
            && let Some((text, resend)) = self.restored.take()
        {
            out.texts
                .push((crate::link::vocab::Severity::Critical, text));
            out.commands.extend(resend);
        }
    }

    /// Keep what the next tick reads (home, the estimator, the obstacle, the
    /// simulator's truth, the inertial samples); returns the fix a tick is for.
    fn keep<'t>(&mut self, now_us: MonitorUs, telemetry: &'t Telemetry) -> Option<&'t GpsRaw> {
        match telemetry {
            Telemetry::HomePosition(h) => {
                if self.converter.is_none() {
                    tracing::info!(
                        lat = h.lat_deg,
                        lon = h.lon_deg,
                        alt_m = h.alt_msl_m,
                        "home (local origin)"
                    );
                    self.converter = Some(crate::monitor::InputConverter::from_home(
                        h,
                        self.protection_radius_m,
                    ));
                }
                None
            }
            Telemetry::GlobalPosition(g) => {
                self.last_global = Some(*g);
                None
            }
            Telemetry::AdsbVehicle(a) => {
                self.last_adsb = Some(a.clone());
                None
            }
            Telemetry::SimState(t) => {
                self.last_sim = Some(*t);
                None
            }
            Telemetry::Imu(r) => {
                self.inertial.on_imu(now_us, *r);
                None
            }
            Telemetry::Attitude(r) => {
                self.inertial.on_attitude(*r);
                None
            }
            Telemetry::Baro(r) => {
                self.inertial.on_baro(*r);
                None
            }
            Telemetry::GpsRaw(fix) => Some(fix),
            _ => None,
        }
    }

    /// Without a HOME_POSITION, and when asked ([`Self::with_home_from_first_fix`]),
    /// the first 3-D fix is home.
    fn home_from_fix(&mut self, fix: &GpsRaw) {
        if self.converter.is_none() && self.home_from_first_fix && fix.fix_type.is_3d() {
            tracing::info!(
                lat = fix.lat_deg,
                lon = fix.lon_deg,
                "no HOME_POSITION: home = the first 3-D fix"
            );
            self.converter = Some(crate::monitor::InputConverter::new(
                driftguard_sitl::geo::Geodetic::from_deg(fix.lat_deg, fix.lon_deg, fix.alt_msl_m),
                self.protection_radius_m,
            ));
        }
    }

    /// The IMU and baro samples paired up to the fix at `t`, into the monitor.
    fn push_samples(&mut self, t: VehicleUs) {
        let monitor = &mut self.monitor;
        let mut baro = Vec::new();
        self.inertial
            .on_fix(t, |s| monitor.push_imu(s), |s| baro.push(s));
        for s in baro {
            self.monitor.push_baro(s);
        }
    }

    /// One tick on the fix, and what it asks of the core: the decision line, the
    /// setpoint, the companion's estimate, the commands and texts, the named
    /// values; the `ins` availability report; the persisted alarm when it changed.
    fn tick_fix(&mut self, t: VehicleUs, fix: &GpsRaw, inputs: &TickInputs, out: &mut BrainOutput) {
        let before = (self.monitor.latched(), self.monitor.response().state());
        let d = self.monitor.tick(t, inputs);
        self.ticks += 1;
        let changed = before != (d.alarm, d.response);
        Self::decision_line(&mut self.line, d, out);
        if d.first_alarm {
            self.alarm_deviation_m = self
                .converter
                .as_ref()
                .and_then(|conv| Self::deviation_m(conv, self.last_sim.as_ref(), fix));
            let num = |v: Option<f64>, digits: usize| {
                v.map_or_else(|| "-".to_owned(), |v| format!("{v:.digits$}"))
            };
            tracing::warn!(
                q = %num(d.q, 2),
                offset_m = %num(self.alarm_deviation_m, 1),
                "GNSS spoofing alarm"
            );
        }
        Self::log_response(d);
        Self::report(d, out);
        // The statistic itself (the decision carries it), reported when `ins` runs.
        let ins_value = d.detector("ins").and(d.ins_statistic);
        let tick = d.tick;
        self.ins_report
            .after_tick(t, self.monitor.ins_status(), ins_value, out);
        out.values.push(("tick", tick as f32));
        if changed {
            self.persist();
        }
    }

    /// The decision as one JSON line, when the log keeps it.
    fn decision_line(line: &mut Vec<u8>, d: &Decision, out: &mut BrainOutput) {
        out.is_event = d.first_alarm || !d.actions.is_empty();
        let want = match out.wanted {
            LineWanted::None => false,
            LineWanted::Events => out.is_event,
            LineWanted::Every => true,
        };
        line.clear();
        if want && d.write_json(line).is_ok() {
            out.decision_line = Some(String::from_utf8_lossy(line).into_owned());
        }
    }

    /// Simulators only: |true position − GNSS fix|, m, from the latest SIM_STATE.
    fn deviation_m(
        conv: &crate::monitor::InputConverter,
        sim: Option<&crate::link::vocab::SimState>,
        fix: &GpsRaw,
    ) -> Option<f64> {
        let frame = conv.frame();
        let enu = |lat: f64, lon: f64, alt: f64| {
            frame.geodetic_to_enu(&driftguard_sitl::geo::Geodetic::from_deg(lat, lon, alt))
        };
        sim.map(|t| {
            (enu(t.lat_deg, t.lon_deg, t.alt_m) - enu(fix.lat_deg, fix.lon_deg, fix.alt_msl_m))
                .norm()
        })
    }

    /// The rollback and the response's STATUSTEXTs, in the log.
    fn log_response(d: &Decision) {
        if let Some(r) = &d.rollback {
            tracing::warn!(
                change_point_us = r.change_point_us,
                detector = r.detector,
                reached_us = r.reached_us,
                limited = r.limited,
                dropped_gnss = r.dropped_gnss,
                "companion filter rolled back; GNSS excluded until the operator's command"
            );
        }
        for a in &d.actions {
            if let crate::monitor::ResponseAction::StatusText { text, .. } = a {
                tracing::info!(%text, "response");
            }
        }
    }

    /// What the core sends for the decision: the setpoint, the companion's
    /// estimate, the response's commands and texts, q and BOCPD's run length.
    fn report(d: &Decision, out: &mut BrainOutput) {
        // ENU → NED for SET_POSITION_TARGET_LOCAL_NED.
        out.setpoint_ned_m_s = d.setpoint_enu_m_s.map(crate::link::vocab::enu_to_ned);
        // The companion's estimate while `extnav` runs: the core streams it as ODOMETRY.
        out.extnav = d.extnav;
        Self::actions(&d.actions, out);
        if let Some(q) = d.q {
            out.values.push(("q", q as f32));
        }
        if let Some(crate::detect::Diagnostics::Bocpd { map_run_length, .. }) =
            d.detector("bocpd").map(|r| r.verdict.diagnostics)
        {
            out.values.push(("map_rl", map_run_length as f32));
        }
    }
}

impl Brain for TickBrain {
    fn describe(&self) -> String {
        self.description.clone()
    }

    fn on_telemetry(&mut self, now_us: MonitorUs, telemetry: &Telemetry, out: &mut BrainOutput) {
        self.say_restored(out);
        let Some(fix) = self.keep(now_us, telemetry) else {
            return;
        };
        self.home_from_fix(fix);
        let Some(conv) = &self.converter else {
            self.fixes_before_home += 1;
            self.inertial.discard();
            return;
        };
        let inputs = conv.convert(
            fix,
            self.last_global.as_ref(),
            self.last_adsb.as_ref(),
            None,
        );
        // The tick's time: the fix's stamp, or our time for an autopilot that never
        // stamps its fixes (the one place the bases meet, `crate::time`).
        let t = if fix.time_us.is_zero() {
            VehicleUs::standing_in_for(now_us)
        } else {
            fix.time_us
        };
        self.push_samples(t);
        self.tick_fix(t, fix, &inputs, out);
    }

    fn on_command_outcome(
        &mut self,
        _now_us: MonitorUs,
        completion: &Completion,
        out: &mut BrainOutput,
    ) {
        let before = self.monitor.response().state();
        let next = self
            .monitor
            .on_command_outcome(&completion.command, completion.outcome);
        Self::actions(next, out);
        if self.monitor.response().state() != before {
            self.persist();
        }
    }

    fn on_link_state(&mut self, _now_us: MonitorUs, state: LinkState) {
        self.connected = state == LinkState::Connected;
        if state == LinkState::Lost {
            // Samples from before an outage never pair with the fixes after it.
            self.inertial.discard();
        }
        // Paused by the core (no tick while lost); the detectors keep their state.
    }

    fn resume_gnss(&mut self, _now_us: MonitorUs) -> bool {
        if self.monitor.rollback().is_none() {
            return false;
        }
        self.monitor.resume_gnss();
        true
    }

    fn spoofing_state(&self) -> SpoofingState {
        if self.monitor.latched() {
            SpoofingState::Detected
        } else {
            SpoofingState::NotSpoofed
        }
    }

    fn ticks(&self) -> u64 {
        self.ticks
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::vocab::{FixType, GpsRaw};

    fn config() -> BrainConfig {
        BrainConfig {
            mode: Mode::Watch,
            model_dir: None,
            goal_enu_m: None,
            obstacle_radius_m: 10.0,
            detector: DetectorOverrides::default(),
            response: Policy::alarm_only(),
            profile: None,
        }
    }

    #[test]
    fn the_shipped_brain_latches_on_the_shipped_primary() {
        let b = TickBrain::from_config(&config()).unwrap_or_else(|e| unreachable!("{e}"));
        assert!(
            b.describe().contains("primary bocpd_dq|ins"),
            "{}",
            b.describe()
        );
        assert_eq!(b.spoofing_state(), SpoofingState::NotSpoofed);
    }

    #[test]
    fn a_restored_alarm_reports_detected_and_resends_the_waiting_command() {
        let mut cfg = config();
        cfg.response = Policy::parse("ekf-source,mode:rtl").unwrap_or_else(|e| unreachable!("{e}"));
        let mut b = TickBrain::from_config(&cfg).unwrap_or_else(|e| unreachable!("{e}"));
        let saved = PersistedAlarm::new(
            VehicleUs::from_us(21_000_000),
            crate::monitor::ResponseState::Waiting { index: 1 },
            "ekf-source,mode:rtl",
        );
        assert_eq!(b.restore(&saved), "waiting");
        assert_eq!(b.spoofing_state(), SpoofingState::Detected);
        assert_eq!(
            b.monitor().first_alarm_us(),
            Some(VehicleUs::from_us(21_000_000))
        );
        assert_eq!(
            b.monitor().response().state(),
            crate::monitor::ResponseState::Waiting { index: 1 }
        );
        // The ekf-source step was started before: the tick navigates on the estimator.
        assert!(b.monitor().response().navigate_on_estimator());
        let mut out = BrainOutput::default();
        let hb = Telemetry::Heartbeat(crate::link::vocab::Heartbeat {
            system_id: 1,
            component_id: 1,
            mav_type: 2,
            autopilot: 3,
            base_mode: 0,
            custom_mode: 4,
            armed: true,
            system_status: crate::link::vocab::SystemStatus::Uninit,
            mavlink_version: 3,
        });
        b.on_telemetry(MonitorUs::from_us(0), &hb, &mut out);
        assert!(
            out.commands.is_empty(),
            "nothing before the vehicle is connected"
        );
        b.on_link_state(MonitorUs::from_us(0), LinkState::Connected);
        b.on_telemetry(MonitorUs::from_us(0), &hb, &mut out);
        assert_eq!(out.texts.len(), 1, "{:?}", out.texts);
        assert!(out.texts[0].1.contains("alarm restored"));
        assert_eq!(out.commands.len(), 1, "{:?}", out.commands);
        // Done under another policy: the configured one starts from its first step.
        let mut b = TickBrain::from_config(&cfg).unwrap_or_else(|e| unreachable!("{e}"));
        let other = PersistedAlarm::new(
            VehicleUs::from_us(5),
            crate::monitor::ResponseState::Done { index: 0 },
            "alarm",
        );
        assert_eq!(b.restore(&other), "waiting");
        assert_eq!(
            b.monitor().response().state(),
            crate::monitor::ResponseState::Waiting { index: 0 }
        );
    }

    #[test]
    fn a_restart_during_extnav_falls_to_the_autopilots_inertial_source() {
        // The restarted companion's filter and its 60 s buffer are gone: there is no
        // clean state to roll back to, so the restored chain skips `extnav` (its
        // filter is not available yet) and lands on `ekf-source`: the autopilot's
        // own dead reckoning, GNSS still out, the tick on its estimate.
        let mut cfg = config();
        cfg.response =
            Policy::parse("extnav,ekf-source,mode:land").unwrap_or_else(|e| unreachable!("{e}"));
        for (saved, state) in [
            (
                crate::monitor::ResponseState::Done { index: 0 },
                crate::monitor::ResponseState::Done { index: 1 },
            ),
            (
                crate::monitor::ResponseState::Waiting { index: 0 },
                crate::monitor::ResponseState::Waiting { index: 1 },
            ),
        ] {
            let mut b = TickBrain::from_config(&cfg).unwrap_or_else(|e| unreachable!("{e}"));
            b.restore(&PersistedAlarm::new(
                VehicleUs::from_us(21_000_000),
                saved,
                "extnav,ekf-source,mode:LAND",
            ));
            let r = b.monitor().response();
            assert_eq!(r.state(), state, "restored from {saved:?}");
            assert!(!r.navigate_on_companion(), "{saved:?}");
            assert!(r.navigate_on_estimator(), "{saved:?}");
            assert_eq!(b.spoofing_state(), SpoofingState::Detected);
        }
    }

    #[test]
    fn an_unknown_primary_is_refused() {
        let mut cfg = config();
        cfg.detector.primary = Some("nope".to_owned());
        assert!(matches!(
            TickBrain::from_config(&cfg),
            Err(BrainError::NoPrimary(p)) if p == "nope"
        ));
    }

    #[test]
    fn fixes_before_home_are_counted_not_ticked() {
        let mut b = TickBrain::from_config(&config()).unwrap_or_else(|e| unreachable!("{e}"));
        let fix = GpsRaw::position(
            VehicleUs::from_us(1),
            47.0,
            8.0,
            500.0,
            FixType::Fix3d,
            Some(10),
        );
        let mut out = BrainOutput::default();
        b.on_telemetry(MonitorUs::from_us(0), &Telemetry::GpsRaw(fix), &mut out);
        assert_eq!((b.ticks(), b.fixes_before_home()), (0, 1));
        let mut b = b.with_home_from_first_fix(true);
        b.on_telemetry(MonitorUs::from_us(0), &Telemetry::GpsRaw(fix), &mut out);
        assert_eq!(b.ticks(), 1);
    }

    /// The real brain in the core: the operator's
    /// MAV_CMD_SET_EKF_SOURCE_SET(1) to component 191 is DENIED before the rollback
    /// and changes nothing; after the paper's drift latched the alarm and the
    /// `extnav` step rolled the companion back, it is ACCEPTED, logged and said, and
    /// the filter applies GNSS again; the same command to the autopilot gets no
    /// answer from us.
    #[test]
    fn the_operator_command_re_admits_gnss_only_after_the_rollback() {
        use crate::daemon::Core;
        use crate::daemon::core::test_core;
        use crate::eval::observe::{push_world_samples, telemetry_from_observation};
        use crate::link::frame::Outbox;
        use crate::link::peer::SyntheticAutopilot;
        use crate::link::vocab::{
            COMPANION_COMPONENT_ID, Command, CommandResult, Outcome, Target, TargetSystem,
        };
        use crate::monitor::ResponseAction;
        use crate::monitor::decision_log::Shared;
        use driftguard_sitl::world::{Command as WorldCommand, World};

        let mut cfg = config();
        cfg.mode = Mode::Fly;
        // The default chain (config's DEFAULT_RESPONSE; the daemon does not import
        // the CLI's config, scripts/ci/10-layering.sh).
        let chain = "extnav,ekf-source,mode:land";
        cfg.response = Policy::parse(chain).unwrap_or_else(|e| unreachable!("{e}"));
        let brain = TickBrain::from_config(&cfg).unwrap_or_else(|e| unreachable!("{e}"));
        let log = Shared::default();
        let mut c = test_core(brain, &log, |core| {
            core.mode = Mode::Fly;
            core.target = TargetSystem::FirstAutopilot;
            core.response_text = chain.to_owned();
        });
        let ap = SyntheticAutopilot { system_id: 1 };
        let mut out = Outbox::default();
        c.on_frame(MonitorUs::from_us(0), &ap.heartbeat(4), &mut out)
            .unwrap_or_else(|e| unreachable!("{e}"));
        let to_us = Target {
            system_id: 1,
            component_id: COMPANION_COMPONENT_ID,
        };
        let resume = Command::SetEkfSourceSet { set: 1 };
        let send = |c: &mut Core<TickBrain>, target: Target| {
            let mut out = Outbox::default();
            c.on_frame(
                MonitorUs::from_us(1_000),
                &ap.routed_command(255, 190, target, &resume),
                &mut out,
            )
            .unwrap_or_else(|e| unreachable!("{e}"));
            out
        };
        // (1) Before any rollback: DENIED, nothing changes.
        let out = send(&mut c, to_us);
        assert_eq!(
            out.command_acks(),
            [(42_007, CommandResult::Denied, 255, 190)]
        );
        assert!(out.texts().is_empty());
        assert!(c.brain().monitor().rollback().is_none());
        assert!(!c.brain().monitor().ins().gnss_excluded());
        assert!(!log.text().contains("gnss_resumed"));

        // The paper's drift until the `extnav` step rolls the companion back.
        let scenario =
            driftguard_sitl::scenario::Scenario::paper().unwrap_or_else(|e| unreachable!("{e}"));
        let mut world = World::new(
            &scenario,
            Some(driftguard_sitl::gnss::AttackKind::Drift),
            900_000_011,
        )
        .unwrap_or_else(|e| unreachable!("{e}"));
        let conv =
            crate::monitor::InputConverter::new(world.frame().home, scenario.obstacle.radius_m);
        let step = |m: &mut crate::monitor::Monitor, world: &mut World| {
            push_world_samples(m, world.imu_samples());
            let tel = telemetry_from_observation(world.observation(), world.frame());
            let inputs = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
            let d = m.tick(VehicleUs::from_us(tel.time_us), &inputs).clone();
            let mut pending: Vec<Command> = d
                .actions
                .iter()
                .filter_map(|a| match a {
                    ResponseAction::Submit(c) => Some(*c),
                    _ => None,
                })
                .collect();
            let mut guard = 0;
            while let Some(cmd) = pending.pop()
                && guard < 16
            {
                guard += 1;
                for a in m.on_command_outcome(&cmd, Outcome::Accepted) {
                    if let ResponseAction::Submit(c) = a {
                        pending.push(*c);
                    }
                }
            }
            let v = d
                .setpoint_enu_m_s
                .map_or(nalgebra::Vector3::zeros(), nalgebra::Vector3::from);
            world.step(&WorldCommand::Velocity(v));
        };
        let mut ticks = 0;
        while c.brain().monitor().rollback().is_none() {
            assert!(ticks < 600, "no rollback by tick {ticks}");
            step(&mut c.brain_mut().monitor, &mut world);
            ticks += 1;
        }
        for _ in 0..5 {
            step(&mut c.brain_mut().monitor, &mut world);
        }
        let applied = c.brain().monitor().ins().gnss_applied();
        assert!(c.brain().monitor().ins().gnss_excluded());

        // (3) To the autopilot, to another system: not ours, no answer, still out.
        for target in [
            Target::autopilot(1),
            Target {
                system_id: 2,
                component_id: COMPANION_COMPONENT_ID,
            },
        ] {
            let out = send(&mut c, target);
            assert!(out.command_acks().is_empty(), "{target:?}: {:?}", &*out);
        }
        assert!(c.brain().monitor().ins().gnss_excluded());
        assert!(!log.text().contains("gnss_resumed"));

        // (2) After the rollback: ACCEPTED, logged, said; GNSS applied again.
        let out = send(&mut c, to_us);
        assert_eq!(
            out.command_acks(),
            [(42_007, CommandResult::Accepted, 255, 190)]
        );
        assert_eq!(
            out.texts(),
            ["driftguard: GNSS re-admitted by operator command"]
        );
        assert!(
            log.text()
                .contains(r#""event":"gnss_resumed","t_us":0,"system_id":255,"component_id":190"#),
            "{}",
            log.text()
        );
        assert!(!c.brain().monitor().ins().gnss_excluded());
        for _ in 0..5 {
            step(&mut c.brain_mut().monitor, &mut world);
        }
        assert!(
            c.brain().monitor().ins().gnss_applied() >= applied + 4,
            "{} after {applied}",
            c.brain().monitor().ins().gnss_applied()
        );
        assert_eq!(c.stats().gnss_resumes, 1);
    }
}
