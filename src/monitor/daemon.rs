//! The companion daemon: a synchronous core ([`Core`]) driven by a thin tokio shell
//! ([`run`]) — STYLE.md "pure tick in an async shell".
//!
//! # The core
//! [`Core`] owns everything with state between frames: the telemetry decoder (the one
//! decode path, [`crate::link::telemetry`]), the heartbeat [`Watchdog`], the MAVLink
//! command protocol ([`CommandTracker`]), the stream requests, the decision log, and
//! the [`Brain`] — the seam to the pure tick (`monitor::tick`), which turns telemetry
//! into decisions and response actions. The core has exactly two entry points, both
//! taking the time as an argument:
//!
//! - [`Core::on_frame`] for every frame received (and, in a replay, every frame of
//!   the recording, our own included);
//! - [`Core::on_timer`] once a second (our HEARTBEAT and GNSS_INTEGRITY).
//!
//! Both first advance the watchdog and the command tracker to `now` and then append
//! the messages to send to `out`. The shell sends them with our identity (the
//! vehicle's system id, component 191) and records every frame received and sent in
//! the `--record` tlog with the same `now` it gave the core.
//!
//! # Replay contract
//! Because every call that can change the core's state is made at the time of a frame
//! that goes into the recording (a timer call always sends our HEARTBEAT), replaying a
//! recording through [`Core::on_frame`] makes the same calls at the same times, and so
//! writes the same decision log byte for byte ([`crate::cli::replay`]). The calls the
//! replay adds (for our own frames) come at times the live core was already advanced
//! to, and advancing twice to the same time changes nothing. Times are quantised to
//! the tlog's 4 µs resolution ([`quantise_us`]) before the core sees them. Known
//! limit: a frame whose send fails is not recorded, so a replay of that session can
//! differ from the live decision log after that point.
//!
//! # Link hazards
//! Garbage, bad CRCs, unknown ids and unknown enum values are dropped by the link layer
//! and counted ([`ShellStats`]); NaN/out-of-range fields and time going backwards are
//! rejected by the decoder before the tick ([`CoreStats::rejected`]); other systems are
//! ignored; MAVLink 1 frames are accepted. A heartbeat timeout is "link lost": the
//! brain pauses its detectors (not reset), GNSS_INTEGRITY reports unknown, and no tick
//! runs until the next autopilot heartbeat (no fake liveness: our own, a camera's or a
//! GCS's heartbeat never counts).
//!
//! # Shutdown
//! The shell stops on its shutdown future (Ctrl-C in `driftguard monitor`), on a fatal
//! link error, or when the receiver ends. It then sends a last STATUSTEXT and
//! GNSS_INTEGRITY (unknown), each send bounded by [`SEND_TIMEOUT`]. A command in flight
//! is abandoned, not resent: the autopilot may or may not have executed it (its ack
//! would tell, and nobody is listening any more); the decision log's `shutdown` line
//! lists such commands so an operator can check the vehicle's state.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Duration;

use thiserror::Error;

use super::decision_log::{DecisionLog, DecisionLogError, Event};
use super::watchdog::{LinkState, Transition, Watchdog};
use crate::config::{Mode, StreamIntervals};
use crate::link::command::{CommandConfig, CommandTracker, Completion, Event as CmdEvent};
use crate::link::encode::{self, Command, Identity, Severity, SpoofingState, Stream, Target};
use crate::link::telemetry::{Decoded, TargetSystem, Telemetry, TelemetryDecoder};
use crate::link::tlog::{TlogError, TlogWriter};
use crate::link::transport::{ErrorClass, Link, LinkError, RateLimit, Received};
use crate::link::{MavHeader, MavMessage};

/// Bound on each send of the shell (a serial port that does not drain).
pub const SEND_TIMEOUT: Duration = Duration::from_secs(1);
/// Period of our HEARTBEAT and GNSS_INTEGRITY (1 Hz).
pub const TIMER_PERIOD: Duration = Duration::from_secs(1);
/// Bound on stopping the receiver task at shutdown.
pub const STOP_TIMEOUT: Duration = Duration::from_secs(2);

/// The tick as the daemon sees it. `monitor::tick` implements it for the real monitor;
/// tests implement scripted brains.
pub trait Brain {
    /// One line describing the model and detectors (the `started` event).
    fn describe(&self) -> String;
    /// A validated telemetry item of the target system (GPS_RAW_INT is the tick).
    fn on_telemetry(&mut self, now_us: u64, telemetry: &Telemetry, out: &mut BrainOutput);
    /// A response command finished (escalate on anything but accepted).
    fn on_command_outcome(&mut self, now_us: u64, completion: &Completion, out: &mut BrainOutput);
    /// The link state changed (lost: pause, do not reset).
    fn on_link_state(&mut self, now_us: u64, state: LinkState);
    /// The verdict GNSS_INTEGRITY reports.
    fn spoofing_state(&self) -> SpoofingState;
    /// Ticks run.
    fn ticks(&self) -> u64;
}

/// What the brain asks for after one call. Cleared by the core before each call.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BrainOutput {
    /// Set by the core before the call: which decision lines the log will keep
    /// (a brain may skip serialising the others).
    pub wanted: LineWanted,
    /// The tick's decision as one JSON line.
    pub decision_line: Option<String>,
    /// The decision carries an event (first alarm, response action): logged at the
    /// default level.
    pub is_event: bool,
    /// Fly mode: velocity setpoint, north-east-down m/s.
    pub setpoint_ned_m_s: Option<[f64; 3]>,
    /// Commands to submit (response steps).
    pub commands: Vec<Command>,
    /// STATUSTEXTs to send.
    pub texts: Vec<(Severity, String)>,
    /// NAMED_VALUE_FLOATs to send (q, MAP run length).
    pub values: Vec<(&'static str, f32)>,
}

/// Which decision lines the decision log keeps.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum LineWanted {
    /// None (no decision log).
    #[default]
    None,
    /// Only ticks that carry an event.
    Events,
    /// Every tick.
    Every,
}

impl BrainOutput {
    fn clear(&mut self) {
        self.decision_line = None;
        self.is_event = false;
        self.setpoint_ned_m_s = None;
        self.commands.clear();
        self.texts.clear();
        self.values.clear();
    }
}

/// Quantise a time to the tlog's resolution (the low 2 bits carry a link id).
#[must_use]
pub fn quantise_us(now_us: u64) -> u64 {
    now_us & !3
}

/// Configuration of the core.
#[derive(Debug, Clone, PartialEq)]
pub struct CoreConfig {
    /// Fly or watch (fly sends a setpoint every tick).
    pub mode: Mode,
    /// Which system to follow.
    pub target: TargetSystem,
    /// Heartbeat timeout (µs).
    pub heartbeat_timeout_us: u64,
    /// Streams to request on connect.
    pub streams: StreamIntervals,
    /// Command protocol bounds.
    pub commands: CommandConfig,
    /// The response policy text (for the `started` line).
    pub response_text: String,
}

/// Counts of the core.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CoreStats {
    /// Frames handed to [`Core::on_frame`].
    pub frames: u64,
    /// Telemetry items of the target system.
    pub telemetry: u64,
    /// Frames rejected by validation (NaN, range, time backwards).
    pub rejected: u64,
    /// Frames from other systems.
    pub other_system: u64,
    /// GNSS fixes dropped because the link was lost.
    pub fixes_while_lost: u64,
    /// Commands completed, by outcome: accepted.
    pub accepted: u64,
    /// Commands completed otherwise.
    pub not_accepted: u64,
}

/// The synchronous core of the daemon (see the module doc).
pub struct Core<B: Brain> {
    cfg: CoreConfig,
    brain: B,
    decoder: TelemetryDecoder,
    watchdog: Watchdog,
    tracker: Option<CommandTracker>,
    system_id: Option<u8>,
    pending: VecDeque<Command>,
    log: DecisionLog,
    stats: CoreStats,
    boot_us: Option<u64>,
    /// The vehicle's time (GPS_RAW_INT.time_usec of the latest fix, µs; 0 before):
    /// the `t_us` of every decision-log event, so that a lockstep rehearsal logs the
    /// same bytes for the same seed however fast the machine is.
    vehicle_us: u64,
    status_id: u16,
    scratch: BrainOutput,
    events: Vec<CmdEvent>,
    finished: bool,
}

impl<B: Brain> std::fmt::Debug for Core<B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Core")
            .field("system_id", &self.system_id)
            .field("link", &self.watchdog.state())
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// Errors of the core and the shell.
#[derive(Debug, Error)]
pub enum DaemonError {
    /// The decision log cannot be written.
    #[error(transparent)]
    DecisionLog(#[from] DecisionLogError),
    /// The recording cannot be written.
    #[error("recording: {0}")]
    Record(#[from] TlogError),
    /// The link failed for good.
    #[error("link: {0}")]
    Link(#[from] LinkError),
}

impl<B: Brain> Core<B> {
    /// A core around `brain`, logging to `log` (writes the `started` line).
    ///
    /// # Errors
    /// [`DaemonError::DecisionLog`].
    pub fn new(cfg: CoreConfig, brain: B, mut log: DecisionLog) -> Result<Self, DaemonError> {
        log.event(&Event::Started {
            mode: cfg.mode.name().to_owned(),
            response: cfg.response_text.clone(),
            model: brain.describe(),
        })?;
        Ok(Self {
            decoder: TelemetryDecoder::new(cfg.target),
            watchdog: Watchdog::new(cfg.heartbeat_timeout_us),
            tracker: None,
            system_id: match cfg.target {
                TargetSystem::Fixed(id) => Some(id),
                TargetSystem::FirstAutopilot => None,
            },
            cfg,
            brain,
            pending: VecDeque::new(),
            log,
            stats: CoreStats::default(),
            boot_us: None,
            vehicle_us: 0,
            status_id: 0,
            scratch: BrainOutput::default(),
            events: Vec::new(),
            finished: false,
        })
    }

    /// The vehicle's system id (ours too), once known.
    #[must_use]
    pub fn system_id(&self) -> Option<u8> {
        self.system_id
    }

    /// Our identity, once the vehicle is known.
    #[must_use]
    pub fn identity(&self) -> Option<Identity> {
        self.system_id.map(Identity::companion)
    }

    /// Liveness of the autopilot.
    #[must_use]
    pub fn link_state(&self) -> LinkState {
        self.watchdog.state()
    }

    /// Counts so far.
    #[must_use]
    pub fn stats(&self) -> CoreStats {
        self.stats
    }

    /// The decoder's counts (by message name, rejections by reason).
    #[must_use]
    pub fn decode_stats(&self) -> &crate::link::telemetry::DecodeStats {
        self.decoder.stats()
    }

    /// The brain.
    #[must_use]
    pub fn brain(&self) -> &B {
        &self.brain
    }

    /// Lines written to the decision log.
    #[must_use]
    pub fn log_lines(&self) -> u64 {
        self.log.lines()
    }

    /// `time_boot_ms` for what we send: the vehicle's time of the latest fix, else
    /// our own time since the first record.
    fn stamp_ms(&self, now_us: u64) -> u32 {
        let us = if self.vehicle_us > 0 {
            self.vehicle_us
        } else {
            now_us.saturating_sub(self.boot_us.unwrap_or(now_us))
        };
        u32::try_from(us / 1_000).unwrap_or(u32::MAX)
    }

    fn target(&self) -> Option<Target> {
        self.system_id.map(Target::autopilot)
    }

    /// Advance the watchdog and the command protocol to `now_us`.
    fn advance(&mut self, now_us: u64, out: &mut Vec<MavMessage>) -> Result<(), DaemonError> {
        self.boot_us.get_or_insert(now_us);
        if let Some(Transition::Lost { silent_us }) = self.watchdog.poll(now_us) {
            self.log.event(&Event::LinkLost {
                t_us: self.vehicle_us,
                silent_us,
            })?;
            tracing::warn!(
                silent_s = silent_us as f64 * 1e-6,
                "link lost: detectors paused"
            );
            self.brain.on_link_state(now_us, LinkState::Lost);
            self.text(
                Severity::Warning,
                "driftguard: link lost, detectors paused",
                out,
            );
        }
        let mut events = std::mem::take(&mut self.events);
        events.clear();
        if let Some(tracker) = self.tracker.as_mut() {
            tracker.poll(now_us, &mut events);
        }
        for e in &events {
            match *e {
                CmdEvent::Transmit(tx) => self.transmit(&tx, out)?,
                CmdEvent::Completed(c) => self.completed(now_us, &c, out)?,
            }
        }
        self.events = events;
        self.submit_pending(now_us, out)
    }

    fn text(&mut self, severity: Severity, text: &str, out: &mut Vec<MavMessage>) {
        self.status_id = self.status_id.wrapping_add(1).max(1);
        match encode::statustext(severity, text, self.status_id) {
            Ok(frames) => out.extend(frames),
            Err(e) => tracing::warn!(%e, "status text not sent"),
        }
    }

    fn completed(
        &mut self,
        now_us: u64,
        c: &Completion,
        out: &mut Vec<MavMessage>,
    ) -> Result<(), DaemonError> {
        let name = c.command.describe();
        self.log.event(&Event::CommandOutcome {
            t_us: self.vehicle_us,
            command: name.clone(),
            outcome: c.outcome.name().to_owned(),
            attempts: c.attempts,
        })?;
        if c.outcome.needs_escalation() {
            self.stats.not_accepted += 1;
        } else {
            self.stats.accepted += 1;
        }
        let is_response = matches!(
            c.command,
            Command::SetMode(_) | Command::SetEkfSourceSet { .. }
        );
        if !is_response {
            if c.outcome.needs_escalation() {
                tracing::info!(command = %name, outcome = c.outcome.name(), "stream request not accepted");
            }
            return Ok(());
        }
        tracing::warn!(command = %name, outcome = c.outcome.name(), attempts = c.attempts, "response command finished");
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
        let mut bo = std::mem::take(&mut self.scratch);
        bo.clear();
        self.brain.on_command_outcome(now_us, c, &mut bo);
        let r = self.apply(now_us, &bo, out);
        self.scratch = bo;
        r
    }

    fn submit_pending(
        &mut self,
        now_us: u64,
        out: &mut Vec<MavMessage>,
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

    /// Log one (re)transmission of a command and queue its COMMAND_LONG:
    /// the first send and every resend go through here.
    fn transmit(
        &mut self,
        tx: &crate::link::command::Transmit,
        out: &mut Vec<MavMessage>,
    ) -> Result<(), DaemonError> {
        self.log.event(&Event::CommandSent {
            t_us: self.vehicle_us,
            command: tx.command.describe(),
            confirmation: tx.confirmation,
        })?;
        out.push(encode::command_long(
            tx.target,
            &tx.command,
            tx.confirmation,
        ));
        Ok(())
    }

    fn request_streams(&mut self) {
        let s = self.cfg.streams;
        // GPS_RAW_INT (the tick) last, after home: when the ticks start, the other
        // inputs of the tick are already streaming.
        let wanted = [
            (Stream::GlobalPositionInt, s.global_position_int_us),
            (Stream::AdsbVehicle, s.adsb_vehicle_us),
            (Stream::SimState, s.sim_state_us),
            (Stream::EkfStatusReport, s.ekf_status_report_us),
        ];
        self.pending.retain(|c| {
            !matches!(
                c,
                Command::SetMessageInterval { .. } | Command::RequestMessage { .. }
            )
        });
        for (stream, interval) in wanted {
            if let Some(us) = interval {
                self.pending.push_back(stream.at_interval(us));
            }
        }
        // Home is the local origin: ask for it once.
        self.pending.push_back(Stream::HomePosition.request_once());
        if let Some(us) = s.gps_raw_int_us {
            self.pending.push_back(Stream::GpsRawInt.at_interval(us));
        }
    }

    /// Apply what the brain asked for, in this order: the decision line, the
    /// commands, the texts, the setpoint, the named values (the last one is the
    /// lockstep SITL's tick message, so everything else of this tick precedes it).
    fn apply(
        &mut self,
        now_us: u64,
        bo: &BrainOutput,
        out: &mut Vec<MavMessage>,
    ) -> Result<(), DaemonError> {
        if let Some(line) = &bo.decision_line {
            self.log.decision(line, bo.is_event)?;
        }
        let target = self.target();
        if let (Some(target), Some(tracker)) = (target, self.tracker.as_mut()) {
            let mut sent = Vec::new();
            let mut refused = Vec::new();
            for &cmd in &bo.commands {
                match tracker.submit(now_us, target, cmd) {
                    Ok(tx) => sent.push(tx),
                    Err(e) => refused.push((cmd, e)),
                }
            }
            for tx in sent {
                tracing::warn!(command = %tx.command.describe(), "response command sent");
                self.log.event(&Event::CommandSent {
                    t_us: self.vehicle_us,
                    command: tx.command.describe(),
                    confirmation: tx.confirmation,
                })?;
                out.push(encode::command_long(
                    tx.target,
                    &tx.command,
                    tx.confirmation,
                ));
            }
            for (cmd, e) in refused {
                self.log.event(&Event::CommandRefused {
                    t_us: self.vehicle_us,
                    command: cmd.describe(),
                    reason: e.to_string(),
                })?;
            }
        }
        for (severity, text) in &bo.texts {
            self.text(*severity, text, out);
        }
        // Per-tick messages carry the time of the fix they answer (a lockstep SITL
        // ignores a tick message stamped earlier than its current tick).
        let stamp_ms = self.stamp_ms(now_us);
        if let (Some(v), Some(target), Mode::Fly) = (bo.setpoint_ned_m_s, target, self.cfg.mode) {
            match encode::velocity_setpoint_ned(target, stamp_ms, v) {
                Ok(m) => out.push(m),
                Err(e) => tracing::warn!(%e, "setpoint not sent"),
            }
        }
        for &(name, value) in &bo.values {
            if let Ok(m) = encode::named_value_float(stamp_ms, name, value) {
                out.push(m);
            }
        }
        Ok(())
    }

    /// One received frame (or one record of a recording) at `now_us`.
    ///
    /// # Errors
    /// [`DaemonError::DecisionLog`] when the decision log cannot be written.
    pub fn on_frame(
        &mut self,
        now_us: u64,
        header: &MavHeader,
        message: &MavMessage,
        out: &mut Vec<MavMessage>,
    ) -> Result<(), DaemonError> {
        self.stats.frames += 1;
        self.advance(now_us, out)?;
        let telemetry = match self.decoder.decode(header, message) {
            Ok(Decoded::Telemetry(t)) => t,
            Ok(Decoded::Ignored) => return Ok(()),
            Ok(Decoded::OtherSystem { .. }) => {
                self.stats.other_system += 1;
                return Ok(());
            }
            Err(e) => {
                self.stats.rejected += 1;
                tracing::debug!(%e, "telemetry rejected");
                return Ok(());
            }
        };
        self.stats.telemetry += 1;
        match &telemetry {
            Telemetry::Heartbeat(hb) => {
                if self.system_id.is_none() {
                    self.system_id = Some(hb.system_id);
                }
                match self.watchdog.on_heartbeat(now_us) {
                    Some(Transition::Connected) => {
                        let system_id = self.system_id.unwrap_or(hb.system_id);
                        self.log.event(&Event::Connected {
                            t_us: self.vehicle_us,
                            system_id,
                        })?;
                        tracing::info!(system_id, "autopilot connected");
                        self.tracker = Some(CommandTracker::new(
                            Identity::companion(system_id),
                            self.cfg.commands,
                        ));
                        self.brain.on_link_state(now_us, LinkState::Connected);
                        self.request_streams();
                        self.submit_pending(now_us, out)?;
                    }
                    Some(Transition::Recovered { outage_us }) => {
                        self.log.event(&Event::LinkRecovered {
                            t_us: self.vehicle_us,
                            outage_us,
                        })?;
                        tracing::info!(outage_s = outage_us as f64 * 1e-6, "link recovered");
                        self.brain.on_link_state(now_us, LinkState::Connected);
                        self.text(Severity::Notice, "driftguard: link recovered", out);
                        // The autopilot may have rebooted: ask for the streams again.
                        self.request_streams();
                        self.submit_pending(now_us, out)?;
                    }
                    _ => {}
                }
            }
            Telemetry::CommandAck(ack) => {
                let done = self.tracker.as_mut().and_then(|t| t.on_ack(now_us, ack));
                if let Some(c) = done {
                    self.completed(now_us, &c, out)?;
                    self.submit_pending(now_us, out)?;
                }
                return Ok(());
            }
            Telemetry::GpsRaw(_) if self.watchdog.state() != LinkState::Connected => {
                // Paused: not a tick until the autopilot's heartbeat is back.
                self.stats.fixes_while_lost += 1;
                return Ok(());
            }
            Telemetry::GpsRaw(fix) => {
                // The decoder guarantees it does not go backwards (except after a
                // reported jump, which restarts the reference: keep the maximum).
                self.vehicle_us = self.vehicle_us.max(fix.time_us);
            }
            _ => {}
        }
        let mut bo = std::mem::take(&mut self.scratch);
        bo.clear();
        bo.wanted = self.log.wanted();
        self.brain.on_telemetry(now_us, &telemetry, &mut bo);
        let r = self.apply(now_us, &bo, out);
        self.scratch = bo;
        r
    }

    /// The 1 Hz timer at `now_us`: our HEARTBEAT and GNSS_INTEGRITY (nothing before
    /// the vehicle is known: our system id is the vehicle's).
    ///
    /// # Errors
    /// As [`Core::on_frame`].
    pub fn on_timer(&mut self, now_us: u64, out: &mut Vec<MavMessage>) -> Result<(), DaemonError> {
        if self.system_id.is_none() {
            return Ok(());
        }
        out.push(encode::heartbeat());
        self.advance(now_us, out)?;
        out.push(encode::gnss_integrity(0, self.integrity()));
        Ok(())
    }

    fn integrity(&self) -> SpoofingState {
        if self.watchdog.state() == LinkState::Connected {
            self.brain.spoofing_state()
        } else {
            SpoofingState::Unknown
        }
    }

    /// Shutdown at `now_us`: a last STATUSTEXT and GNSS_INTEGRITY (unknown), then
    /// [`Core::finish`] once they are sent.
    ///
    /// # Errors
    /// As [`Core::on_frame`].
    pub fn on_shutdown(
        &mut self,
        now_us: u64,
        out: &mut Vec<MavMessage>,
    ) -> Result<(), DaemonError> {
        if self.system_id.is_none() {
            return Ok(());
        }
        self.advance(now_us, out)?;
        self.text(Severity::Notice, "driftguard: monitor stopping", out);
        out.push(encode::gnss_integrity(0, SpoofingState::Unknown));
        Ok(())
    }

    /// End of the session: the `shutdown` line with the commands abandoned in
    /// flight. Idempotent.
    ///
    /// # Errors
    /// [`DaemonError::DecisionLog`].
    pub fn finish(&mut self) -> Result<(), DaemonError> {
        if self.finished {
            return Ok(());
        }
        self.finished = true;
        let in_flight: Vec<String> = self
            .tracker
            .as_mut()
            .map(CommandTracker::clear)
            .unwrap_or_default()
            .iter()
            .map(Command::describe)
            .collect();
        if !in_flight.is_empty() {
            tracing::warn!(?in_flight, "commands abandoned in flight at shutdown");
        }
        self.log.event(&Event::Shutdown {
            t_us: self.vehicle_us,
            in_flight,
            ticks: self.brain.ticks(),
        })?;
        Ok(())
    }
}

/// The wall clock of the shell: µs since the UNIX epoch at start, advanced by a
/// monotonic clock (so it never goes backwards when the system time is stepped).
#[derive(Debug, Clone, Copy)]
pub struct ShellClock {
    base_unix_us: u64,
    start: tokio::time::Instant,
}

impl ShellClock {
    /// Start now.
    #[must_use]
    pub fn start() -> Self {
        let base_unix_us = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX));
        Self {
            base_unix_us,
            start: tokio::time::Instant::now(),
        }
    }

    /// Quantised µs (see [`quantise_us`]).
    #[must_use]
    pub fn now_us(&self) -> u64 {
        let elapsed = u64::try_from(self.start.elapsed().as_micros()).unwrap_or(u64::MAX);
        quantise_us(self.base_unix_us.saturating_add(elapsed))
    }
}

/// Counts of the shell (what the link layer dropped before the core).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ShellStats {
    /// Frames received and handed to the core.
    pub received: u64,
    /// CRC-valid frames the parser rejected (unknown enum values, bad payloads).
    pub parse_errors: u64,
    /// Of those, unknown enum values.
    pub invalid_enum: u64,
    /// Other transient receive errors.
    pub transient: u64,
    /// Frames sent.
    pub sent: u64,
    /// Sends that failed (not sent, not recorded).
    pub send_failures: u64,
}

/// Why the shell stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The shutdown future completed.
    Shutdown,
    /// The receiver ended (fatal link error reported separately).
    ReceiverEnded,
}

/// What [`run`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunSummary {
    /// Why it stopped.
    pub stop: StopReason,
    /// Link-layer counts.
    pub shell: ShellStats,
}

/// Where the shell records (`--record`).
pub type Recorder = TlogWriter<Box<dyn std::io::Write + Send>>;

async fn send_all(
    link: &Link,
    identity: Option<Identity>,
    now_us: u64,
    out: &mut Vec<MavMessage>,
    recorder: &mut Option<Recorder>,
    stats: &mut ShellStats,
    limit: &mut RateLimit,
) -> Result<(), DaemonError> {
    let Some(identity) = identity else {
        out.clear();
        return Ok(());
    };
    let header = identity.header(0);
    for m in out.drain(..) {
        match tokio::time::timeout(SEND_TIMEOUT, link.send_as(header, &m)).await {
            Ok(Ok(sent)) => {
                stats.sent += 1;
                if let Some(r) = recorder.as_mut() {
                    r.write_frame(now_us, &sent.frame)?;
                }
            }
            Ok(Err(e)) if e.class() == ErrorClass::Fatal => return Err(e.into()),
            Ok(Err(e)) => {
                stats.send_failures += 1;
                if let Some(n) = limit.admit(now_us) {
                    tracing::warn!(%e, suppressed = n, "send failed");
                }
            }
            Err(_) => {
                stats.send_failures += 1;
                if let Some(n) = limit.admit(now_us) {
                    tracing::warn!(suppressed = n, "send timed out");
                }
            }
        }
    }
    if let Some(r) = recorder.as_mut() {
        r.flush()?;
    }
    Ok(())
}

/// Run the shell over `link` until `shutdown` completes or the link fails for good.
///
/// One task receives (bounded by the link's receive timeout) and forwards frames over
/// a channel; this loop owns the core and does every send, so frames are processed
/// and recorded in one order. A select over the shutdown future, the 1 Hz timer and
/// the channel; every wait is bounded.
///
/// # Errors
/// [`DaemonError::Link`] on a fatal link error, [`DaemonError::DecisionLog`] /
/// [`DaemonError::Record`] when the logs cannot be written. The core is finished
/// (its `shutdown` line written) in every case but a decision-log failure.
pub async fn run<B: Brain>(
    link: Arc<Link>,
    core: &mut Core<B>,
    mut recorder: Option<Recorder>,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<RunSummary, DaemonError> {
    let clock = ShellClock::start();
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Result<Received, LinkError>>(256);
    let receiver = {
        let link = Arc::clone(&link);
        tokio::spawn(async move {
            loop {
                let r = link.recv().await;
                let fatal = matches!(&r, Err(e) if e.class() == ErrorClass::Fatal);
                let silent = matches!(&r, Err(e) if e.class() == ErrorClass::Silent);
                if !silent && tx.send(r).await.is_err() {
                    break;
                }
                if fatal {
                    break;
                }
            }
        })
    };
    let mut stats = ShellStats::default();
    let mut limit = RateLimit::new(5_000_000);
    let mut out: Vec<MavMessage> = Vec::with_capacity(16);
    let mut timer = tokio::time::interval(TIMER_PERIOD);
    timer.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    tokio::pin!(shutdown);
    let result: Result<StopReason, DaemonError> = loop {
        tokio::select! {
            biased;
            () = &mut shutdown => break Ok(StopReason::Shutdown),
            r = rx.recv() => match r {
                None => break Ok(StopReason::ReceiverEnded),
                Some(Ok(frame)) => {
                    let now_us = clock.now_us();
                    stats.received += 1;
                    if let Some(r) = recorder.as_mut()
                        && let Err(e) = r.write_frame(now_us, &frame.frame)
                    {
                        break Err(e.into());
                    }
                    if let Err(e) = core.on_frame(now_us, &frame.header, &frame.message, &mut out) {
                        break Err(e);
                    }
                    if let Err(e) = send_all(&link, core.identity(), now_us, &mut out, &mut recorder, &mut stats, &mut limit).await {
                        break Err(e);
                    }
                }
                Some(Err(e)) => match e.class() {
                    ErrorClass::Fatal => break Err(e.into()),
                    _ => {
                        if let LinkError::Parse { invalid_enum, .. } = &e {
                            stats.parse_errors += 1;
                            stats.invalid_enum += u64::from(*invalid_enum);
                        } else {
                            stats.transient += 1;
                        }
                        if let Some(n) = limit.admit(clock.now_us()) {
                            tracing::warn!(%e, suppressed = n, "frame skipped");
                        }
                    }
                },
            },
            _ = timer.tick() => {
                let now_us = clock.now_us();
                if let Err(e) = core.on_timer(now_us, &mut out) {
                    break Err(e);
                }
                if let Err(e) = send_all(&link, core.identity(), now_us, &mut out, &mut recorder, &mut stats, &mut limit).await {
                    break Err(e);
                }
            }
        }
    };
    // Designed shutdown: a last word to the GCS (bounded sends), then the receiver.
    if !matches!(result, Err(DaemonError::Link(_))) {
        let now_us = clock.now_us();
        if core.on_shutdown(now_us, &mut out).is_ok() {
            let _ = send_all(
                &link,
                core.identity(),
                now_us,
                &mut out,
                &mut recorder,
                &mut stats,
                &mut limit,
            )
            .await;
        }
    }
    receiver.abort();
    let _ = tokio::time::timeout(STOP_TIMEOUT, receiver).await;
    let finished = core.finish();
    if let Some(mut r) = recorder {
        r.flush()?;
    }
    let stop = result?;
    finished?;
    Ok(RunSummary { stop, shell: stats })
}

/// Counts of [`replay_into`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayCounts {
    /// Records decoded from the recording.
    pub records: u64,
    /// Records whose time is earlier than the previous record's (delivered anyway,
    /// at the previous record's time: the core's time never goes backwards).
    pub timestamps_backwards: u64,
}

/// Replay a recording through `core`: every record, in order, at its record time
/// (see the module's replay contract), then [`Core::finish`]. What the core asks to
/// send is dropped.
///
/// # Errors
/// [`DaemonError::Record`] when reading fails (bad content is counted by the reader),
/// [`DaemonError::DecisionLog`].
pub fn replay_into<R: std::io::Read, B: Brain>(
    reader: &mut crate::link::tlog::TlogReader<R>,
    core: &mut Core<B>,
) -> Result<ReplayCounts, DaemonError> {
    let mut counts = ReplayCounts::default();
    let mut out = Vec::new();
    let mut last_us = 0u64;
    while let Some(entry) = reader.next_entry()? {
        let mut now_us = entry.time_us();
        if now_us < last_us {
            counts.timestamps_backwards += 1;
            now_us = last_us;
        }
        last_us = now_us;
        core.on_frame(now_us, &entry.header, &entry.message, &mut out)?;
        out.clear();
    }
    counts.records = reader.records();
    core.finish()?;
    Ok(counts)
}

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
    Tick(#[from] super::tick::TickError),
    /// `detector.primary` names no detector of this model.
    #[error("detector.primary: no detector {0:?} for this model")]
    NoPrimary(String),
    /// The default scenario (goal, cruise speed, limits) cannot be loaded.
    #[error("scenario: {0}")]
    Scenario(String),
}

/// The real brain: the pure tick ([`super::tick::Monitor`]) fed through the one
/// telemetry conversion ([`super::tick::InputConverter`]).
///
/// - Detectors: `standard_detectors`; the latching (primary) one is
///   `detector.primary`, by default the shipped primary (`bocpd_dq`, BOCPD on Δq: the
///   paper's BOCPD on q never alarms with the shipped model, see notes/eval.md).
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
/// - Each tick sends NAMED_VALUE_FLOAT `q`, `map_rl` (BOCPD's MAP run length) and
///   `tick` (the tick number; the lockstep SITL's tick message in `rehearse`).
pub struct TickBrain {
    monitor: super::tick::Monitor,
    protection_radius_m: f64,
    converter: Option<super::tick::InputConverter>,
    last_global: Option<crate::link::telemetry::GlobalPosition>,
    last_adsb: Option<crate::link::telemetry::AdsbVehicle>,
    last_sim: Option<crate::link::telemetry::SimState>,
    alarm_deviation_m: Option<f64>,
    line: Vec<u8>,
    ticks: u64,
    fixes_before_home: u64,
    home_from_first_fix: bool,
    description: String,
}

impl std::fmt::Debug for TickBrain {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TickBrain")
            .field("description", &self.description)
            .field("ticks", &self.ticks)
            .finish_non_exhaustive()
    }
}

impl TickBrain {
    /// The brain for a validated monitor configuration: the model (shipped or
    /// `model_dir`), the default scenario's goal, cruise speed and limits (goal
    /// overridden by `mission.goal_enu_m`), the standard detectors with the paper's
    /// BOCPD (overridden by `[detector]`), the response policy.
    ///
    /// # Errors
    /// [`BrainError`] naming what could not be built.
    pub fn from_config(cfg: &crate::config::MonitorConfig) -> Result<Self, BrainError> {
        use super::tick::{DetectorSlot, Signal, TickConfig, standard_detectors};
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
        let mut detectors = standard_detectors(&cal, None)?;
        let d = &cfg.detector;
        if d.hazard.is_some() || d.tau.is_some() || d.warmup.is_some() {
            let var = cal.sigma0 * cal.sigma0;
            let mut bc = crate::detect::bocpd::BocpdConfig {
                hazard: super::tick::PAPER_HAZARD,
                tau: super::tick::PAPER_TAU,
                warmup: super::tick::PAPER_WARMUP,
                ..crate::detect::bocpd::BocpdConfig::default()
            };
            if let Some(h) = d.hazard {
                bc.hazard = h;
            }
            if let Some(t) = d.tau {
                bc.tau = t;
            }
            if let Some(w) = d.warmup {
                bc.warmup = w;
            }
            let bocpd = crate::detect::Bocpd::new(
                crate::detect::GaussianKnownVariance::new(cal.mu0, var, var)?,
                bc,
            )?;
            detectors[0] = DetectorSlot::new("bocpd", Signal::Q, Box::new(bocpd));
        }
        let primary = d.primary.as_deref().unwrap_or(super::tick::SHIPPED_PRIMARY);
        tick_cfg.primary = match super::tick::detector_index(&detectors, primary) {
            Some(i) => i,
            // The shipped primary exists only for the shipped model's calibration.
            None if d.primary.is_none() => 0,
            None => return Err(BrainError::NoPrimary(primary.to_owned())),
        };
        let labels: Vec<&str> = detectors.iter().map(|s| s.label).collect();
        let description = format!(
            "model {model_name} (hidden {}, mu0 {:.4}, sigma0 {:.4}); detectors {}; primary {}",
            model.meta.hidden,
            cal.mu0,
            cal.sigma0,
            labels.join(","),
            labels.get(tick_cfg.primary).copied().unwrap_or("?"),
        );
        let monitor =
            super::tick::Monitor::new(tick_cfg, model.policy(), detectors, cfg.response.clone())?;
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
        })
    }

    /// The tick.
    #[must_use]
    pub fn monitor(&self) -> &super::tick::Monitor {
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

    fn actions(actions: &[super::ResponseAction], out: &mut BrainOutput) {
        for a in actions {
            match a {
                super::ResponseAction::Submit(c) => out.commands.push(*c),
                super::ResponseAction::StatusText { severity, text } => {
                    out.texts.push((*severity, text.clone()));
                }
                super::ResponseAction::NavigateOnEstimator => {}
            }
        }
    }
}

impl Brain for TickBrain {
    fn describe(&self) -> String {
        self.description.clone()
    }

    fn on_telemetry(&mut self, now_us: u64, telemetry: &Telemetry, out: &mut BrainOutput) {
        let fix = match telemetry {
            Telemetry::HomePosition(h) => {
                if self.converter.is_none() {
                    tracing::info!(
                        lat = h.lat_deg,
                        lon = h.lon_deg,
                        alt_m = h.alt_msl_m,
                        "home (local origin)"
                    );
                    self.converter = Some(super::tick::InputConverter::from_home(
                        h,
                        self.protection_radius_m,
                    ));
                }
                return;
            }
            Telemetry::GlobalPosition(g) => {
                self.last_global = Some(*g);
                return;
            }
            Telemetry::AdsbVehicle(a) => {
                self.last_adsb = Some(a.clone());
                return;
            }
            Telemetry::SimState(t) => {
                self.last_sim = Some(*t);
                return;
            }
            Telemetry::GpsRaw(fix) => fix,
            _ => return,
        };
        if self.converter.is_none() && self.home_from_first_fix && fix.fix_type.is_3d() {
            tracing::info!(
                lat = fix.lat_deg,
                lon = fix.lon_deg,
                "no HOME_POSITION: home = the first 3-D fix"
            );
            self.converter = Some(super::tick::InputConverter::new(
                driftguard_sitl::geo::Geodetic::from_deg(fix.lat_deg, fix.lon_deg, fix.alt_msl_m),
                self.protection_radius_m,
            ));
        }
        let Some(conv) = &self.converter else {
            self.fixes_before_home += 1;
            return;
        };
        let inputs = conv.convert(
            fix,
            self.last_global.as_ref(),
            self.last_adsb.as_ref(),
            None,
        );
        let t_us = if fix.time_us > 0 { fix.time_us } else { now_us };
        let d = self.monitor.tick(t_us, &inputs);
        self.ticks += 1;
        out.is_event = d.first_alarm || !d.actions.is_empty();
        let want = match out.wanted {
            LineWanted::None => false,
            LineWanted::Events => out.is_event,
            LineWanted::Every => true,
        };
        self.line.clear();
        if want && d.write_json(&mut self.line).is_ok() {
            out.decision_line = Some(String::from_utf8_lossy(&self.line).into_owned());
        }
        if d.first_alarm {
            let frame = conv.frame();
            let enu = |lat: f64, lon: f64, alt: f64| {
                frame.geodetic_to_enu(&driftguard_sitl::geo::Geodetic::from_deg(lat, lon, alt))
            };
            self.alarm_deviation_m = self.last_sim.map(|t| {
                (enu(t.lat_deg, t.lon_deg, t.alt_m) - enu(fix.lat_deg, fix.lon_deg, fix.alt_msl_m))
                    .norm()
            });
            tracing::warn!(q = ?d.q, deviation_m = ?self.alarm_deviation_m, "GNSS spoofing alarm");
        }
        // ENU → NED for SET_POSITION_TARGET_LOCAL_NED.
        out.setpoint_ned_m_s = d.setpoint_enu_m_s.map(|v| [v[1], v[0], -v[2]]);
        Self::actions(&d.actions, out);
        if let Some(q) = d.q {
            out.values.push(("q", q as f32));
        }
        if let Some(crate::detect::Diagnostics::Bocpd { map_run_length, .. }) =
            d.detector("bocpd").map(|r| r.verdict.diagnostics)
        {
            out.values.push(("map_rl", map_run_length as f32));
        }
        out.values.push(("tick", d.tick as f32));
    }

    fn on_command_outcome(&mut self, _now_us: u64, completion: &Completion, out: &mut BrainOutput) {
        let next = self
            .monitor
            .on_command_outcome(&completion.command, completion.outcome);
        Self::actions(next, out);
    }

    fn on_link_state(&mut self, _now_us: u64, _state: LinkState) {
        // Paused by the core (no tick while lost); the detectors keep their state.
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
