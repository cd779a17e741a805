//! The daemon's synchronous core ([`Core`]): everything with state between frames,
//! with no I/O and no clock — the tokio shell ([`super::shell`]) and the replay
//! ([`replay_into`]) drive it.
//!
//! [`Core`] owns the telemetry decoder (the one decode path,
//! [`crate::link::telemetry`]), the heartbeat [`Watchdog`], the MAVLink command
//! protocol ([`CommandTracker`], `protocol.rs`), the stream requests, the decision log,
//! and the [`Brain`] — the seam to the pure tick ([`crate::monitor`]), which turns
//! telemetry into decisions and response actions ([`super::brain::TickBrain`] is the
//! real one). Its entry points all take the time as an argument:
//!
//! - [`Core::on_frame`] for every MAVLink frame received (and, in a replay, every
//!   frame of the recording, our own included): decoded, then the steps of
//!   [`Core::on_telemetry`];
//! - [`Core::on_telemetry`], the one door for a validated vocabulary record from any
//!   source (a decoded frame, a flight log's record: `docs/architecture.md`, "Where a
//!   new telemetry source plugs in"): stream bookkeeping, the link's own messages
//!   (heartbeats, acks, operator commands and TIMESYNC: `operator.rs`), the stamp
//!   checks (`stamps.rs`, [`super::clock`]), then the brain, and what it asked for (`extnav.rs` streams
//!   the companion's estimate);
//! - [`Core::on_timer`] once a second (our HEARTBEAT and GNSS_INTEGRITY).
//!
//! Each first advances the watchdog and the command tracker to `now` and then queues
//! the messages to send in an [`Outbox`]. The shell sends them with our identity (the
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
//! and counted ([`super::ShellStats`]); NaN/out-of-range fields and time going
//! backwards are rejected by the decoder before the tick ([`CoreStats::rejected`]);
//! other systems are ignored; MAVLink 1 frames are accepted. A heartbeat timeout is
//! "link lost": the brain pauses its detectors (not reset), GNSS_INTEGRITY reports
//! unknown, and no tick runs until the next autopilot heartbeat (no fake liveness: our
//! own, a camera's or a GCS's heartbeat never counts).

mod config;
mod extnav;
mod operator;
mod protocol;
mod px4;
mod readiness;
mod stamps;
#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_px4;
mod upsample;

use std::collections::VecDeque;

use thiserror::Error;

use super::clock::VehicleClock;
use super::requests::Requests;
use crate::link::command::{CommandTracker, Completion, Event as CmdEvent};
use crate::link::frame::{Inbound, Outbox};
use crate::link::replay::{Item, Record, RecordSink, RecordSource, replay};
use crate::link::telemetry::{DecodeStats, Decoded, TelemetryDecoder};
use crate::link::tlog::TlogError;
use crate::link::transport::LinkError;
use crate::link::vocab::{
    Command, GlobalOrigin, Heartbeat, HomePosition, Identity, ImuSource,
    MAV_CMD_EXTERNAL_POSITION_ESTIMATE, OdometryFrames, Severity, SpoofingState, Stream, Target,
    TargetSystem, Telemetry,
};
use crate::monitor::ExtNavEstimate;
use crate::monitor::decision_log::{DecisionLog, DecisionLogError, Event, LineWanted};
use crate::monitor::watchdog::{LinkState, Transition, Watchdog};
use crate::time::{MonitorUs, VehicleUs};
pub use config::{CoreConfig, CoreStats, StreamIntervals};
use extnav::ExtNavStream;
use stamps::SampleClocks;

pub use px4::{MODE_CONFIRM_US, RESTORE_REMINDER_US};

/// The tick as the daemon sees it. `monitor::tick` implements it for the real monitor;
/// tests implement scripted brains.
pub trait Brain {
    /// One line describing the model and detectors (the `started` event).
    fn describe(&self) -> String;
    /// A validated telemetry item of the target system (GPS_RAW_INT is the tick).
    fn on_telemetry(&mut self, now_us: MonitorUs, telemetry: &Telemetry, out: &mut BrainOutput);
    /// A response command finished (escalate on anything but accepted).
    fn on_command_outcome(
        &mut self,
        now_us: MonitorUs,
        completion: &Completion,
        out: &mut BrainOutput,
    );
    /// The link state changed (lost: pause, do not reset).
    fn on_link_state(&mut self, now_us: MonitorUs, state: LinkState);
    /// The operator's command re-admits GNSS into the companion's filter after the
    /// `extnav` rollback ([`crate::monitor::Monitor::resume_gnss`]). True when a
    /// rollback had happened and GNSS is now admitted again (the core answers
    /// ACCEPTED), false when there is nothing to resume (DENIED). By default
    /// nothing to resume (scripted brains).
    fn resume_gnss(&mut self, _now_us: MonitorUs) -> bool {
        false
    }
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
    /// NAMED_VALUE_FLOATs to send (q, MAP run length, ins).
    pub values: Vec<(&'static str, f32)>,
    /// Daemon events to log (the `ins` availability changes), after the decision line.
    pub events: Vec<Event>,
    /// The companion's estimate while an `extnav` response step runs
    /// ([`crate::monitor::Decision::extnav`]): the core streams it to the vehicle as
    /// ODOMETRY, one per tick, and sends MAV_CMD_EXTERNAL_POSITION_ESTIMATE at the
    /// first tick of each stream (see [`Core`]'s ExternalNav section).
    pub extnav: Option<ExtNavEstimate>,
}

impl BrainOutput {
    fn clear(&mut self) {
        self.decision_line = None;
        self.is_event = false;
        self.setpoint_ned_m_s = None;
        self.commands.clear();
        self.texts.clear();
        self.values.clear();
        self.events.clear();
        self.extnav = None;
    }
}

/// Quantise a time to the tlog's resolution (the low 2 bits carry a link id):
/// [`MonitorUs::quantised`].
#[must_use]
pub fn quantise_us(now: MonitorUs) -> MonitorUs {
    now.quantised()
}

/// The request a telemetry item answers.
fn stream_of(t: &Telemetry) -> Option<Stream> {
    match t {
        Telemetry::GpsRaw(_) => Some(Stream::GpsRawInt),
        Telemetry::GlobalPosition(_) => Some(Stream::GlobalPositionInt),
        Telemetry::HomePosition(_) => Some(Stream::HomePosition),
        Telemetry::AdsbVehicle(_) => Some(Stream::AdsbVehicle),
        Telemetry::SimState(_) => Some(Stream::SimState),
        Telemetry::EkfStatus(_) => Some(Stream::EkfStatusReport),
        Telemetry::Imu(i) => Some(match i.source {
            ImuSource::HighresImu => Stream::HighresImu,
            ImuSource::ScaledImu => Stream::ScaledImu,
            ImuSource::RawImu => Stream::RawImu,
            // A flight log's samples answer no request.
            ImuSource::FlightLog => return None,
        }),
        Telemetry::Attitude(_) => Some(Stream::Attitude),
        Telemetry::Baro(_) => Some(Stream::ScaledPressure),
        _ => None,
    }
}

/// The nominal period of the GNSS fixes: the requested GPS_RAW_INT interval
/// (default 200 ms, 5 Hz).
fn cfg_gps_interval_us(cfg: &CoreConfig) -> u64 {
    cfg.streams
        .gps_raw_int_us
        .and_then(|us| u64::try_from(us).ok())
        .filter(|&us| us > 0)
        .unwrap_or(200_000)
}

/// Whether a step leaves anything for the next one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Flow {
    /// Go on with the item.
    Continue,
    /// The item is dealt with (answered, counted or dropped).
    Done,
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
    /// Our time of the first call (the base of `time_boot_ms` before any fix).
    boot_us: Option<MonitorUs>,
    /// The vehicle's time (GPS_RAW_INT.time_usec of the latest fix, µs; 0 before):
    /// the `t_us` of every decision-log event, so that a lockstep rehearsal logs the
    /// same bytes for the same seed however fast the machine is.
    vehicle_us: VehicleUs,
    /// The latest accepted, stamped fix: (its mapped time, `now` when it came)
    /// (the clock TIMESYNC is answered on).
    last_fix_us: Option<(VehicleUs, MonitorUs)>,
    status_id: u16,
    scratch: BrainOutput,
    events: Vec<CmdEvent>,
    finished: bool,
    clock: VehicleClock,
    /// One clock per inertial message (HIGHRES_IMU, SCALED_IMU, RAW_IMU, ATTITUDE,
    /// SCALED_PRESSURE): their stamps are checked apart from the fixes' clock.
    sample_clocks: SampleClocks,
    requests: Requests,
    /// Our time of the last tick, of the last (re)connection.
    last_tick_us: Option<MonitorUs>,
    connected_us: Option<MonitorUs>,
    /// "Not monitoring" was said (and not yet taken back).
    not_monitoring: bool,
    /// The vehicle's home (HOME_POSITION): the origin of the ExternalNav estimate.
    home: Option<HomePosition>,
    /// The autopilot's local origin (GPS_GLOBAL_ORIGIN), once it sent it: where
    /// ODOMETRY's NED frame is (ArduPilot's HOME_POSITION.x/y/z are zeros).
    origin: Option<GlobalOrigin>,
    /// The ODOMETRY convention of the vehicle's autopilot (from its HEARTBEAT).
    odometry_frames: OdometryFrames,
    extnav: ExtNavStream,
    /// Stream requests already said (at info) to be refused: a request the autopilot
    /// never answers is asked again with a back-off for the whole flight, and each
    /// further refusal is said at debug only (the decision log keeps every outcome).
    refused_streams: std::collections::BTreeSet<String>,
    /// The readiness probe at connect ([`CoreConfig::readiness`]).
    probe: Option<readiness::Probe>,
    /// The PX4 side: modes, EKF2_GPS_CTRL and its restore (`px4.rs`).
    px4: px4::Px4State,
    /// ODOMETRY between ticks for PX4 (`upsample.rs`).
    upsample: upsample::Upsampler,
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
        let clock = VehicleClock::new(cfg_gps_interval_us(&cfg));
        let cfg_probe = cfg.readiness.clone().map(readiness::Probe::new);
        let s = cfg.streams;
        let mut requests = Requests::new(
            &[
                (Stream::GlobalPositionInt, s.global_position_int_us),
                (Stream::AdsbVehicle, s.adsb_vehicle_us),
                (Stream::SimState, s.sim_state_us),
                (Stream::EkfStatusReport, s.ekf_status_report_us),
            ],
            s.gps_raw_int_us,
        )
        .with_optional(Stream::HighresImu, s.imu_us)
        .with_optional(Stream::Attitude, s.attitude_us)
        .with_optional(Stream::ScaledPressure, s.scaled_pressure_us);
        if let Some(us) = s.imu_us {
            requests = requests
                .with_fallback(Stream::ScaledImu, us, Stream::HighresImu)
                .with_fallback(Stream::RawImu, us, Stream::ScaledImu);
        }
        let period = |us: Option<i32>| {
            VehicleClock::new(
                us.and_then(|us| u64::try_from(us).ok())
                    .filter(|&us| us > 0)
                    .unwrap_or(20_000),
            )
        };
        let sample_clocks = SampleClocks {
            highres_imu: period(s.imu_us),
            scaled_imu: period(s.imu_us),
            raw_imu: period(s.imu_us),
            log_imu: period(s.imu_us),
            attitude: period(s.attitude_us),
            baro: period(s.scaled_pressure_us),
        };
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
            vehicle_us: VehicleUs::ZERO,
            last_fix_us: None,
            status_id: 0,
            scratch: BrainOutput::default(),
            events: Vec::new(),
            finished: false,
            clock,
            sample_clocks,
            requests,
            last_tick_us: None,
            connected_us: None,
            not_monitoring: false,
            home: None,
            origin: None,
            odometry_frames: OdometryFrames::ArduPilot,
            extnav: ExtNavStream::default(),
            refused_streams: std::collections::BTreeSet::new(),
            probe: cfg_probe,
            px4: px4::Px4State::default(),
            upsample: upsample::Upsampler::default(),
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
    pub fn decode_stats(&self) -> &DecodeStats {
        self.decoder.stats()
    }

    /// The brain.
    #[must_use]
    pub fn brain(&self) -> &B {
        &self.brain
    }

    /// The brain, mutably (tests that drive the real brain's monitor between frames).
    #[cfg(test)]
    pub(crate) fn brain_mut(&mut self) -> &mut B {
        &mut self.brain
    }

    /// Lines written to the decision log.
    #[must_use]
    pub fn log_lines(&self) -> u64 {
        self.log.lines()
    }

    /// Write one daemon event to the decision log now: `driftguard monitor` writes
    /// its `restored_alarm` line with it, right after the `started` line.
    ///
    /// # Errors
    /// [`DaemonError::DecisionLog`].
    pub fn log_event(&mut self, event: &Event) -> Result<(), DaemonError> {
        self.log.event(event)?;
        Ok(())
    }

    /// `time_boot_ms` for what we send: the vehicle's time of the latest fix, else
    /// our own time since the first record.
    fn stamp_ms(&self, now_us: MonitorUs) -> u32 {
        let us = if self.vehicle_us.is_zero() {
            now_us.saturating_sub(self.boot_us.unwrap_or(now_us))
        } else {
            self.vehicle_us.as_us()
        };
        u32::try_from(us / 1_000).unwrap_or(u32::MAX)
    }

    fn target(&self) -> Option<Target> {
        self.system_id.map(Target::autopilot)
    }

    /// Advance the watchdog and the command protocol to `now_us`.
    fn advance(&mut self, now_us: MonitorUs, out: &mut Outbox) -> Result<(), DaemonError> {
        self.boot_us.get_or_insert(now_us);
        self.poll_readiness(now_us, out)?;
        self.px4_poll(now_us, out)?;
        if let Some(Transition::Lost { silent_us }) = self.watchdog.poll(now_us) {
            self.log.event(&Event::LinkLost {
                t_us: self.vehicle_us,
                silent_us,
            })?;
            let silent_s = format!("{:.1}", silent_us as f64 * 1e-6);
            if self.cfg.passive {
                tracing::info!(%silent_s, "no autopilot heartbeat in the recording: detectors paused");
            } else {
                tracing::warn!(%silent_s, "link lost: detectors paused");
            }
            self.brain.on_link_state(now_us, LinkState::Lost);
            self.text(
                Severity::Warning,
                "driftguard: link lost, detectors paused",
                out,
            );
        }
        let mut events = std::mem::take(&mut self.events);
        events.clear();
        // While the link is lost nothing is resent and nothing times out: a command
        // whose every retry fell in an outage is not abandoned; it goes again (with a
        // fresh set of attempts) when the link returns.
        if self.watchdog.state() == LinkState::Connected
            && let Some(tracker) = self.tracker.as_mut()
        {
            tracker.poll(now_us, &mut events);
        }
        for e in &events {
            match *e {
                CmdEvent::Transmit(tx) => self.transmit(&tx, out)?,
                CmdEvent::Completed(c) => self.completed(now_us, &c, out)?,
            }
        }
        self.events = events;
        if !self.cfg.passive && self.watchdog.state() == LinkState::Connected {
            self.queue_requests(now_us);
        }
        self.submit_pending(now_us, out)
    }

    /// The readiness probe's resends, and its findings once: logged (info when
    /// ready, warn otherwise), a STATUSTEXT per problem, one decision-log line.
    fn poll_readiness(&mut self, now_us: MonitorUs, out: &mut Outbox) -> Result<(), DaemonError> {
        let Some(findings) = self.probe.as_mut().and_then(|p| p.poll(now_us, out)) else {
            return Ok(());
        };
        use crate::monitor::readiness::{Finding, Summary};
        let summary = Summary::of(&findings);
        for f in &findings {
            match f {
                Finding::Ready { .. } => tracing::info!("{f}"),
                Finding::NotReady { .. } => {
                    tracing::warn!("{f}");
                    self.text(Severity::Warning, &format!("driftguard: {f}"), out);
                }
                Finding::Unknown { .. } => tracing::warn!("{f}"),
            }
        }
        // An autopilot that does not answer would otherwise send a GCS one text per
        // parameter and step: one per step says it (console and log keep each line).
        let mut unknown: Vec<(String, usize)> = Vec::new();
        for f in &findings {
            if matches!(f, Finding::Unknown { .. }) {
                let step = f.step().spec();
                match unknown.iter_mut().find(|(s, _)| *s == step) {
                    Some((_, n)) => *n += 1,
                    None => unknown.push((step, 1)),
                }
            }
        }
        for (step, n) in unknown {
            let text = format!(
                "driftguard: {step} unknown: {n} parameter(s) not answered in {} s",
                readiness::WAIT_US / 1_000_000
            );
            self.text(Severity::Warning, &text, out);
        }
        if summary.all_ready() {
            tracing::info!("{summary}");
        } else {
            tracing::warn!("{summary}");
        }
        self.log.event(&Event::Readiness {
            t_us: self.vehicle_us,
            ready: summary.all_ready(),
            summary: summary.to_string(),
            findings: findings.iter().map(ToString::to_string).collect(),
        })?;
        Ok(())
    }

    fn text(&mut self, severity: Severity, text: &str, out: &mut Outbox) {
        self.status_id = self.status_id.wrapping_add(1).max(1);
        if let Err(e) = out.statustext(severity, text, self.status_id) {
            tracing::warn!(%e, "status text not sent");
        }
    }

    /// One received frame (or one frame of a recording) at `now_us`: decoded by the
    /// one decode path ([`crate::link::telemetry`]), then the steps of
    /// [`Core::on_telemetry`].
    ///
    /// # Errors
    /// [`DaemonError::DecisionLog`] when the decision log cannot be written.
    pub fn on_frame(
        &mut self,
        now_us: MonitorUs,
        frame: &impl Inbound,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        self.stats.frames += 1;
        self.advance(now_us, out)?;
        match self.decoder.decode(frame.header(), frame.message()) {
            Ok(Decoded::Telemetry(t)) => self.accept(now_us, t, out),
            Ok(Decoded::Ignored) => Ok(()),
            Ok(Decoded::OtherSystem { .. }) => {
                self.stats.other_system += 1;
                Ok(())
            }
            Err(e) => {
                self.stats.rejected += 1;
                tracing::debug!(%e, "telemetry rejected");
                Ok(())
            }
        }
    }

    /// The door into the brain for every source of telemetry: one validated
    /// vocabulary record at `now_us` (a decoded frame comes through here from
    /// [`Core::on_frame`]; a flight log's records come straight here). The link's
    /// bookkeeping (stream answers, heartbeats and the watchdog, stamps) runs on it as
    /// on a decoded frame, so a flight log and its exported tlog take the same steps.
    ///
    /// # Errors
    /// [`DaemonError::DecisionLog`] when the decision log cannot be written.
    pub fn on_telemetry(
        &mut self,
        now_us: MonitorUs,
        telemetry: Telemetry,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        self.advance(now_us, out)?;
        self.accept(now_us, telemetry, out)
    }

    /// The steps after the decode: stream bookkeeping, the link's own messages, the
    /// stamps, then the brain.
    fn accept(
        &mut self,
        now_us: MonitorUs,
        telemetry: Telemetry,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        self.stats.telemetry += 1;
        self.answered_by_data(now_us, &telemetry, out)?;
        if self.link_message(now_us, &telemetry, out)? == Flow::Done {
            return Ok(());
        }
        let mut telemetry = telemetry;
        if !self.sample_stamp(now_us, &mut telemetry) {
            self.stats.sample_stamps_dropped += 1;
            return Ok(());
        }
        if let Telemetry::GpsRaw(fix) = &mut telemetry
            && self.stamp_fix(now_us, fix, out)? == Flow::Done
        {
            return Ok(());
        }
        self.upsample_sample(now_us, &telemetry, out);
        self.tick_brain(now_us, &telemetry, out)
    }

    /// A stream's data answers its request if the ack was lost: the next request
    /// goes now, not after the ack timeouts (start-up on a lossy link).
    fn answered_by_data(
        &mut self,
        now_us: MonitorUs,
        telemetry: &Telemetry,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        let Some(stream) = stream_of(telemetry) else {
            return Ok(());
        };
        if let Some(cmd) = self.requests.sent(stream)
            && let Some(done) = self.tracker.as_mut().and_then(|t| t.answered(now_us, &cmd))
        {
            self.completed(now_us, &done, out)?;
            self.submit_pending(now_us, out)?;
        }
        self.requests.on_message(stream);
        Ok(())
    }

    /// The messages the core itself answers or keeps (heartbeats, commands, acks,
    /// TIMESYNC, home and origin), and the samples a lost link pauses.
    fn link_message(
        &mut self,
        now_us: MonitorUs,
        telemetry: &Telemetry,
        out: &mut Outbox,
    ) -> Result<Flow, DaemonError> {
        let connected = self.watchdog.state() == LinkState::Connected;
        match telemetry {
            Telemetry::Heartbeat(hb) => self.on_heartbeat(now_us, hb, out)?,
            Telemetry::CompanionCommand(c) => {
                self.companion_command(now_us, c, out)?;
                return Ok(Flow::Done);
            }
            Telemetry::TimesyncRequest(r) => {
                self.answer_timesync(now_us, r, out);
                return Ok(Flow::Done);
            }
            Telemetry::CommandAck(ack) if ack.command_id == MAV_CMD_EXTERNAL_POSITION_ESTIMATE => {
                self.position_estimate_ack(ack);
                return Ok(Flow::Done);
            }
            Telemetry::ParamValue(p) => {
                if let Some(probe) = self.probe.as_mut()
                    && let Some(to) = probe.target()
                    && probe.on_param(to, p)
                {
                    self.poll_readiness(now_us, out)?;
                }
                self.px4_param(now_us, p, out)?;
                return Ok(Flow::Done);
            }
            Telemetry::HomePosition(h) => self.on_home(h),
            Telemetry::GlobalOrigin(o) => self.on_origin(o),
            Telemetry::CommandAck(ack) => {
                let done = self.tracker.as_mut().and_then(|t| t.on_ack(now_us, ack));
                if let Some(c) = done {
                    self.completed(now_us, &c, out)?;
                    self.submit_pending(now_us, out)?;
                }
                return Ok(Flow::Done);
            }
            Telemetry::GpsRaw(_) if !connected => {
                // Paused: not a tick until the autopilot's heartbeat is back.
                self.stats.fixes_while_lost += 1;
                return Ok(Flow::Done);
            }
            Telemetry::Imu(_) | Telemetry::Attitude(_) | Telemetry::Baro(_) if !connected => {
                self.stats.samples_while_lost += 1;
                return Ok(Flow::Done);
            }
            _ => {}
        }
        Ok(Flow::Continue)
    }

    /// A HEARTBEAT: the vehicle's identity and autopilot, and the watchdog's
    /// transitions (connected: the command protocol starts and the streams are asked
    /// for; recovered: what was in flight goes again and lost streams are asked for).
    fn on_heartbeat(
        &mut self,
        now_us: MonitorUs,
        hb: &Heartbeat,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        if self.system_id.is_none() {
            self.system_id = Some(hb.system_id);
        }
        self.odometry_frames = OdometryFrames::for_autopilot(hb.autopilot);
        match self.watchdog.on_heartbeat(now_us) {
            Some(Transition::Connected) => {
                self.connected_us = Some(now_us);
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
                self.request_streams(now_us);
                self.submit_pending(now_us, out)?;
                if let Some(p) = self.probe.as_mut() {
                    p.set_stack(crate::link::vocab::FlightStack::for_autopilot(hb.autopilot));
                    p.start(
                        now_us,
                        Target {
                            system_id,
                            component_id: hb.component_id,
                        },
                        out,
                    );
                }
            }
            Some(Transition::Recovered { outage_us }) => {
                self.connected_us = Some(now_us);
                self.log.event(&Event::LinkRecovered {
                    t_us: self.vehicle_us,
                    outage_us,
                })?;
                tracing::info!(outage_s = %format!("{:.1}", outage_us as f64 * 1e-6), "link recovered");
                self.brain.on_link_state(now_us, LinkState::Connected);
                self.text(Severity::Notice, "driftguard: link recovered", out);
                self.resume_commands(now_us, out)?;
                // What was not answered is asked for again; a stream that stopped is
                // asked for again if it stays away; a reboot during the outage shows
                // in the clock and asks for all.
                self.recover_streams(now_us);
                self.submit_pending(now_us, out)?;
            }
            _ => {}
        }
        self.px4_heartbeat(now_us, hb, out)
    }

    /// The brain's call for one item, then what it asked for.
    fn tick_brain(
        &mut self,
        now_us: MonitorUs,
        telemetry: &Telemetry,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        let mut bo = std::mem::take(&mut self.scratch);
        bo.clear();
        bo.wanted = self.log.wanted();
        let ticks = self.brain.ticks();
        self.brain.on_telemetry(now_us, telemetry, &mut bo);
        if self.brain.ticks() > ticks {
            self.last_tick_us = Some(now_us);
            self.end_extnav_if_stopped(bo.extnav.is_some());
        }
        let r = self.apply(now_us, &bo, out);
        self.scratch = bo;
        r
    }

    /// The 1 Hz timer at `now_us`: our HEARTBEAT and GNSS_INTEGRITY (nothing before
    /// the vehicle is known: our system id is the vehicle's).
    ///
    /// # Errors
    /// As [`Core::on_frame`].
    pub fn on_timer(&mut self, now_us: MonitorUs, out: &mut Outbox) -> Result<(), DaemonError> {
        if self.system_id.is_none() {
            return Ok(());
        }
        out.heartbeat();
        self.advance(now_us, out)?;
        self.say_monitoring(now_us, out)?;
        out.gnss_integrity(0, self.integrity(now_us));
        Ok(())
    }

    /// Ticks ran within the last heartbeat timeout.
    fn ticking(&self, now_us: MonitorUs) -> bool {
        self.last_tick_us
            .is_some_and(|t| now_us.saturating_sub(t) <= self.cfg.heartbeat_timeout_us)
    }

    /// GNSS_INTEGRITY's verdict: a latched alarm is reported whatever the link does;
    /// otherwise the brain's verdict only while it ticks (never NOT_SPOOFED for a
    /// vehicle the monitor cannot see).
    fn integrity(&self, now_us: MonitorUs) -> SpoofingState {
        let verdict = self.brain.spoofing_state();
        if matches!(verdict, SpoofingState::Detected | SpoofingState::Mitigated) {
            return verdict;
        }
        if self.watchdog.state() == LinkState::Connected && self.ticking(now_us) {
            verdict
        } else {
            SpoofingState::Unknown
        }
    }

    /// One STATUSTEXT and one decision-log event when the monitor stops ticking on a
    /// connected link (with the reason), and when it ticks again.
    fn say_monitoring(&mut self, now_us: MonitorUs, out: &mut Outbox) -> Result<(), DaemonError> {
        if self.cfg.passive || self.watchdog.state() != LinkState::Connected {
            return Ok(());
        }
        let ticking = self.ticking(now_us);
        if ticking && self.not_monitoring {
            self.not_monitoring = false;
            self.log.event(&Event::Monitoring {
                t_us: self.vehicle_us,
            })?;
            tracing::info!("monitoring again");
            self.text(Severity::Notice, "driftguard: monitoring", out);
        }
        let settled = self
            .connected_us
            .is_some_and(|t| now_us.saturating_sub(t) >= self.cfg.heartbeat_timeout_us);
        if !ticking && !self.not_monitoring && settled {
            self.not_monitoring = true;
            let reason = if !self.requests.arrived(Stream::HomePosition) {
                "no HOME_POSITION yet"
            } else if self.last_tick_us.is_none() {
                "no GPS_RAW_INT fixes"
            } else {
                "no GPS_RAW_INT fixes for a while"
            };
            self.log.event(&Event::NotMonitoring {
                t_us: self.vehicle_us,
                reason: reason.to_owned(),
            })?;
            tracing::warn!(reason, "not monitoring: GNSS_INTEGRITY unknown");
            self.text(
                Severity::Warning,
                &format!("driftguard: not monitoring: {reason}"),
                out,
            );
        }
        Ok(())
    }

    /// Shutdown at `now_us`: a last STATUSTEXT and GNSS_INTEGRITY (unknown), then
    /// [`Core::finish`] once they are sent.
    ///
    /// # Errors
    /// As [`Core::on_frame`].
    pub fn on_shutdown(&mut self, now_us: MonitorUs, out: &mut Outbox) -> Result<(), DaemonError> {
        if self.system_id.is_none() {
            return Ok(());
        }
        self.advance(now_us, out)?;
        self.text(Severity::Notice, "driftguard: monitor stopping", out);
        out.gnss_integrity(0, SpoofingState::Unknown);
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
        if self.stats.odometry_sent > 0 || self.stats.odometry_skipped > 0 {
            tracing::info!(
                odometry_sent = self.stats.odometry_sent,
                odometry_skipped = self.stats.odometry_skipped,
                position_estimates_sent = self.stats.position_estimates_sent,
                position_estimates_accepted = self.stats.position_estimates_accepted,
                "ExternalNav stream"
            );
        }
        Ok(())
    }
}

/// The core as a [`RecordSink`]: every record at the replay's monotonic time.
struct CoreSink<'a, B: Brain> {
    core: &'a mut Core<B>,
    out: Outbox,
}

impl<B: Brain> RecordSink for CoreSink<'_, B> {
    type Error = DaemonError;

    fn on_record(&mut self, record: &Record<'_>) -> Result<(), DaemonError> {
        match record.item {
            Item::Frame(entry) => self.core.on_frame(record.now_us, entry, &mut self.out)?,
            Item::Telemetry(t) => {
                self.core
                    .on_telemetry(record.now_us, t.clone(), &mut self.out)?
            }
        }
        self.out.clear();
        Ok(())
    }
}

/// Replay a recording through `core` with the one replay loop
/// ([`crate::link::replay::replay`]): every record, in order, at its record time, a
/// record earlier than the latest at the latest's time (the core's time never goes
/// backwards; see the module's replay contract), then [`Core::finish`]. What the core
/// asks to send is dropped.
///
/// # Errors
/// [`DaemonError::Record`] when reading fails (bad content is counted by the reader),
/// [`DaemonError::DecisionLog`].
pub fn replay_into<R: RecordSource, B: Brain>(
    reader: &mut R,
    core: &mut Core<B>,
) -> Result<crate::link::replay::ReplayCounts, DaemonError> {
    let mut sink = CoreSink {
        core,
        out: Outbox::default(),
    };
    let counts = replay(reader, &mut sink).map_err(|e| match e {
        crate::link::replay::ReplayError::Read(e) => DaemonError::Record(e),
        crate::link::replay::ReplayError::Sink(e) => e,
    })?;
    sink.core.finish()?;
    Ok(counts)
}

/// Test support for the daemon's unit tests (here and in the brain): a core around
/// `brain` that logs events to `log`, on the tests' config as `adjust` leaves it.
/// Before `adjust`: watch mode for vehicle system 1 ([`TargetSystem::Fixed`]),
/// 3 s heartbeat timeout, GPS_RAW_INT every 200 ms, HIGHRES_IMU, ATTITUDE and
/// SCALED_PRESSURE every 20 ms, no other stream, default command timing, the
/// `alarm` response, not passive.
#[cfg(test)]
pub(crate) fn test_core<B: Brain>(
    brain: B,
    log: &crate::monitor::decision_log::Shared,
    adjust: impl FnOnce(&mut CoreConfig),
) -> Core<B> {
    let mut cfg = CoreConfig {
        mode: crate::monitor::Mode::Watch,
        target: TargetSystem::Fixed(1),
        heartbeat_timeout_us: 3_000_000,
        streams: StreamIntervals {
            gps_raw_int_us: Some(200_000),
            global_position_int_us: None,
            adsb_vehicle_us: None,
            sim_state_us: None,
            ekf_status_report_us: None,
            imu_us: Some(20_000),
            attitude_us: Some(20_000),
            scaled_pressure_us: Some(20_000),
        },
        commands: crate::link::command::CommandConfig::default(),
        response_text: "alarm".to_owned(),
        passive: false,
        readiness: None,
    };
    adjust(&mut cfg);
    let log = DecisionLog::new(
        Box::new(log.clone()),
        crate::monitor::decision_log::LogLevel::Event,
    );
    Core::new(cfg, brain, log).unwrap_or_else(|e| unreachable!("{e}"))
}
