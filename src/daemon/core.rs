//! The daemon's synchronous core ([`Core`]): everything with state between frames,
//! with no I/O and no clock — the tokio shell ([`super::shell`]) and the replay
//! ([`replay_into`]) drive it.
//!
//! [`Core`] owns the telemetry decoder (the one decode path,
//! [`crate::link::telemetry`]), the heartbeat [`Watchdog`], the MAVLink command
//! protocol ([`CommandTracker`]), the stream requests, the decision log, and the
//! [`Brain`] — the seam to the pure tick ([`crate::monitor`]), which turns telemetry
//! into decisions and response actions ([`super::brain::TickBrain`] is the real one).
//! The core has exactly two entry points, both taking the time as an argument:
//!
//! - [`Core::on_frame`] for every frame received (and, in a replay, every frame of
//!   the recording, our own included);
//! - [`Core::on_timer`] once a second (our HEARTBEAT and GNSS_INTEGRITY).
//!
//! Both first advance the watchdog and the command tracker to `now` and then queue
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
//! # ExternalNav (issue 14)
//! While the brain's output carries an estimate ([`BrainOutput::extnav`], filled from
//! [`crate::monitor::Decision::extnav`] while an `extnav` response step runs), every
//! tick queues one ODOMETRY for the vehicle ([`crate::link::encode::odometry`]: NED
//! about the autopilot's origin, frames labelled for the autopilot its HEARTBEAT
//! names), before the tick's setpoint and named values (so a lockstep SITL has it
//! before it steps). The first tick of each stream also sends
//! MAV_CMD_EXTERNAL_POSITION_ESTIMATE (COMMAND_INT, the estimate's latitude and
//! longitude from HOME_POSITION, accuracy = the horizontal σ), once and outside the
//! command protocol's retries: its refusal (ArduPilot takes it only while
//! dead-reckoning) is logged and changes nothing. Nothing is streamed before the
//! vehicle and its home are known, while the link is lost, or in a passive replay
//! (counted in [`CoreStats::odometry_skipped`]). All of it goes through the same
//! [`Outbox`] and pinned identity as every other frame.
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
//! command (42007 to component 1). Counted in [`CoreStats::companion_commands`]
//! and [`CoreStats::gnss_resumes`].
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
//! ([`CoreStats::timesyncs_unanswered`]); PX4 asks again. Nothing else changes. A
//! replay answers at the recorded times, and the answers are dropped like all it
//! sends.
//!
//! # Link hazards
//! Garbage, bad CRCs, unknown ids and unknown enum values are dropped by the link layer
//! and counted ([`super::ShellStats`]); NaN/out-of-range fields and time going
//! backwards are rejected by the decoder before the tick ([`CoreStats::rejected`]);
//! other systems are ignored; MAVLink 1 frames are accepted. A heartbeat timeout is
//! "link lost": the brain pauses its detectors (not reset), GNSS_INTEGRITY reports
//! unknown, and no tick runs until the next autopilot heartbeat (no fake liveness: our
//! own, a camera's or a GCS's heartbeat never counts).

use std::collections::VecDeque;

use thiserror::Error;

use super::clock::{Stamp, VehicleClock};
use super::requests::Requests;
use crate::link::command::{
    CommandConfig, CommandTracker, Completion, Event as CmdEvent, Transmit,
};
use crate::link::frame::{Inbound, Outbox};
use crate::link::replay::{Record, RecordSink, replay};
use crate::link::telemetry::{DecodeStats, Decoded, TelemetryDecoder};
use crate::link::tlog::{TlogError, TlogReader};
use crate::link::transport::LinkError;
use crate::link::vocab::{
    Command, CommandAck, CommandResult, CompanionCommand, ExternalNavNed, GPS_GLOBAL_ORIGIN_ID,
    GlobalOrigin, HomePosition, Identity, ImuSource, MAV_CMD_EXTERNAL_POSITION_ESTIMATE,
    MAV_CMD_SET_EKF_SOURCE_SET, OdometryFrames, Severity, SpoofingState, Stream, Target,
    TargetSystem, Telemetry, north_east_m, offset_lat_lon_deg,
};
use crate::monitor::decision_log::{DecisionLog, DecisionLogError, Event, LineWanted};
use crate::monitor::watchdog::{LinkState, Transition, Watchdog};
use crate::monitor::{ExtNavEstimate, Mode};

/// Requested stream intervals (µs); `None` = not requested.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamIntervals {
    /// GPS_RAW_INT: the tick's clock.
    pub gps_raw_int_us: Option<i32>,
    /// GLOBAL_POSITION_INT: the autopilot's estimate.
    pub global_position_int_us: Option<i32>,
    /// ADSB_VEHICLE: traffic (the obstacle).
    pub adsb_vehicle_us: Option<i32>,
    /// SIM_STATE: ground truth (simulators; a real autopilot ignores or refuses it).
    pub sim_state_us: Option<i32>,
    /// EKF_STATUS_REPORT.
    pub ekf_status_report_us: Option<i32>,
    /// The IMU (optional): HIGHRES_IMU, and if refused SCALED_IMU, then RAW_IMU.
    pub imu_us: Option<i32>,
    /// ATTITUDE (optional; paired with each IMU sample).
    pub attitude_us: Option<i32>,
    /// SCALED_PRESSURE (optional).
    pub scaled_pressure_us: Option<i32>,
}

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
    /// The operator's command re-admits GNSS into the companion's filter after the
    /// `extnav` rollback ([`crate::monitor::Monitor::resume_gnss`]). True when a
    /// rollback had happened and GNSS is now admitted again (the core answers
    /// ACCEPTED), false when there is nothing to resume (DENIED). By default
    /// nothing to resume (scripted brains).
    fn resume_gnss(&mut self, _now_us: u64) -> bool {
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
    /// Replaying a recording that driftguard did not make: nothing is asked of the
    /// autopilot (no stream requests), so nothing is reported about requests.
    pub passive: bool,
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
    /// GNSS fixes dropped because their stamp was implausible ([`VehicleClock`]).
    pub implausible_stamps: u64,
    /// GNSS fixes dropped as repeats of the previous one (same stamp).
    pub repeated_stamps: u64,
    /// Re-synchronisations of the vehicle's clock (reboots, steps).
    pub time_resyncs: u64,
    /// IMU, ATTITUDE and SCALED_PRESSURE samples dropped because the link was lost.
    pub samples_while_lost: u64,
    /// Inertial samples dropped for their stamp (implausible, repeated, or 0), judged
    /// per message by its own [`VehicleClock`] (never the fixes').
    pub sample_stamps_dropped: u64,
    /// Commands completed, by outcome: accepted.
    pub accepted: u64,
    /// Commands completed otherwise.
    pub not_accepted: u64,
    /// ODOMETRY messages queued for the vehicle (the ExternalNav stream).
    pub odometry_sent: u64,
    /// Ticks with an ExternalNav estimate that could not be streamed (vehicle or
    /// HOME_POSITION not known yet, link lost, or an estimate the encoder refused).
    pub odometry_skipped: u64,
    /// MAV_CMD_EXTERNAL_POSITION_ESTIMATE sent (one per ExternalNav stream).
    pub position_estimates_sent: u64,
    /// Of which answered ACCEPTED.
    pub position_estimates_accepted: u64,
    /// COMMAND_LONG / COMMAND_INT addressed to the companion (each answered with a
    /// COMMAND_ACK to its sender).
    pub companion_commands: u64,
    /// Of which re-admitted GNSS (MAV_CMD_SET_EKF_SOURCE_SET(1) after a rollback,
    /// answered ACCEPTED).
    pub gnss_resumes: u64,
    /// TIMESYNC requests of the vehicle answered.
    pub timesyncs_answered: u64,
    /// TIMESYNC requests before the first stamped fix (no clock to answer on).
    pub timesyncs_unanswered: u64,
}

/// The ExternalNav stream's state in the core.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct ExtNavStream {
    /// Streaming now (the last tick carried an estimate).
    active: bool,
    /// ODOMETRY.reset_counter: incremented at the start of each stream (each one
    /// starts from the companion filter's rollback, a jump the autopilot must take
    /// as a reset, not fuse as a measurement).
    resets: u8,
    /// The one-shot MAV_CMD_EXTERNAL_POSITION_ESTIMATE of this stream is sent.
    position_estimate_sent: bool,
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
    /// The latest accepted, stamped fix: (its mapped time, `now` when it came), µs
    /// (the clock TIMESYNC is answered on).
    last_fix_us: Option<(u64, u64)>,
    status_id: u16,
    scratch: BrainOutput,
    events: Vec<CmdEvent>,
    finished: bool,
    clock: VehicleClock,
    /// One clock per inertial message (HIGHRES_IMU, SCALED_IMU, RAW_IMU, ATTITUDE,
    /// SCALED_PRESSURE): their stamps are checked apart from the fixes' clock.
    sample_clocks: [VehicleClock; 5],
    requests: Requests,
    /// Our time of the last tick, of the last (re)connection.
    last_tick_us: Option<u64>,
    connected_us: Option<u64>,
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
        let sample_clocks = [
            period(s.imu_us),
            period(s.imu_us),
            period(s.imu_us),
            period(s.attitude_us),
            period(s.scaled_pressure_us),
        ];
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

    // ---- restart hook (issue 11, defect 6; owned by the restart work) ----
    /// Write one daemon event to the decision log now: `driftguard monitor` writes
    /// its `restored_alarm` line with it, right after the `started` line.
    ///
    /// # Errors
    /// [`DaemonError::DecisionLog`].
    pub fn log_event(&mut self, event: &Event) -> Result<(), DaemonError> {
        self.log.event(event)?;
        Ok(())
    }
    // ---- end of the restart hook ----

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
    fn advance(&mut self, now_us: u64, out: &mut Outbox) -> Result<(), DaemonError> {
        self.boot_us.get_or_insert(now_us);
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

    /// The requests due now, onto the command queue.
    fn queue_requests(&mut self, now_us: u64) {
        let mut due = Vec::new();
        self.requests.due(now_us, &mut due);
        self.pending.extend(due);
    }

    fn text(&mut self, severity: Severity, text: &str, out: &mut Outbox) {
        self.status_id = self.status_id.wrapping_add(1).max(1);
        if let Err(e) = out.statustext(severity, text, self.status_id) {
            tracing::warn!(%e, "status text not sent");
        }
    }

    fn completed(
        &mut self,
        now_us: u64,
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
            Command::SetMode(_) | Command::SetEkfSourceSet { .. }
        );
        if !is_response {
            self.requests.on_outcome(now_us, &c.command, c.outcome);
            // A refusal may wake a fallback (the next IMU message): queue it now.
            if !self.cfg.passive && self.watchdog.state() == LinkState::Connected {
                self.queue_requests(now_us);
            }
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

    fn submit_pending(&mut self, now_us: u64, out: &mut Outbox) -> Result<(), DaemonError> {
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
    fn resume_commands(&mut self, now_us: u64, out: &mut Outbox) -> Result<(), DaemonError> {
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
    fn transmit(&mut self, tx: &Transmit, out: &mut Outbox) -> Result<(), DaemonError> {
        self.log.event(&Event::CommandSent {
            t_us: self.vehicle_us,
            command: tx.command.describe(),
            confirmation: tx.confirmation,
        })?;
        out.command_long(tx.target, &tx.command, tx.confirmation);
        Ok(())
    }

    /// Ask for everything the tick needs (again): on connection, recovery, reboot.
    fn request_streams(&mut self, now_us: u64) {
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
    fn recover_streams(&mut self, now_us: u64) {
        if self.cfg.passive {
            return;
        }
        self.requests.recover(now_us);
        self.queue_requests(now_us);
    }

    /// Apply what the brain asked for, in this order: the decision line, the
    /// commands, the texts, the setpoint, the named values (the last one is the
    /// lockstep SITL's tick message, so everything else of this tick precedes it).
    fn apply(
        &mut self,
        now_us: u64,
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
        for (severity, text) in &bo.texts {
            self.text(*severity, text, out);
        }
        // Per-tick messages carry the time of the fix they answer (a lockstep SITL
        // ignores a tick message stamped earlier than its current tick).
        let stamp_ms = self.stamp_ms(now_us);
        if let Some(est) = &bo.extnav {
            self.stream_extnav(est, out);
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

    /// One tick's ExternalNav estimate onto the link: ODOMETRY (NED about the origin:
    /// home's local position added), and at the first tick of a stream
    /// MAV_CMD_EXTERNAL_POSITION_ESTIMATE with the estimate's latitude and longitude
    /// (from HOME_POSITION). Only to the known vehicle, over a connected link, once
    /// its home is known; otherwise counted as skipped. Never in a passive replay.
    fn stream_extnav(&mut self, est: &ExtNavEstimate, out: &mut Outbox) {
        if self.cfg.passive {
            return;
        }
        let (Some(target), Some(home), LinkState::Connected) =
            (self.target(), self.home, self.watchdog.state())
        else {
            self.stats.odometry_skipped += 1;
            return;
        };
        let starting = !self.extnav.active;
        if starting {
            self.extnav = ExtNavStream {
                active: true,
                resets: self.extnav.resets.wrapping_add(1),
                position_estimate_sent: false,
            };
            tracing::warn!(
                resets = self.extnav.resets,
                "ExternalNav stream started: ODOMETRY to the autopilot every tick"
            );
        }
        if starting && self.origin.is_none() && self.odometry_frames == OdometryFrames::ArduPilot {
            // ArduPilot's HOME_POSITION does not say where home is in its local frame;
            // GPS_GLOBAL_ORIGIN does (sent on the next frame's advance).
            self.pending.push_back(Command::RequestMessage {
                message_id: GPS_GLOBAL_ORIGIN_ID,
            });
        }
        let ned = ExternalNavNed::from_enu_about_home(
            est.t_us,
            est.pos_enu_m,
            est.vel_enu_m_s,
            est.pos_sigma_m,
            est.vel_sigma_m_s,
            self.home_about_origin(&home),
            self.extnav.resets,
        );
        if !self.extnav.position_estimate_sent {
            self.extnav.position_estimate_sent = true;
            let (lat, lon) = offset_lat_lon_deg(
                home.lat_deg,
                home.lon_deg,
                est.pos_enu_m[1],
                est.pos_enu_m[0],
            );
            match out.external_position_estimate(
                target,
                est.t_us,
                lat,
                lon,
                ned.horizontal_sigma_m(),
            ) {
                Ok(()) => self.stats.position_estimates_sent += 1,
                Err(e) => tracing::warn!(%e, "EXTERNAL_POSITION_ESTIMATE not sent"),
            }
        }
        match out.odometry(&ned, self.odometry_frames) {
            Ok(()) => self.stats.odometry_sent += 1,
            Err(e) => {
                self.stats.odometry_skipped += 1;
                tracing::warn!(%e, "ODOMETRY not sent");
            }
        }
    }

    /// Home in the autopilot's local NED frame: from GPS_GLOBAL_ORIGIN when the
    /// autopilot sent it (north/east on the tangent plane at the origin, down = the
    /// origin's altitude minus home's), else HOME_POSITION's x, y, z.
    fn home_about_origin(&self, home: &HomePosition) -> [f64; 3] {
        match self.origin {
            Some(o) => {
                let (n, e) = north_east_m(o.lat_deg, o.lon_deg, home.lat_deg, home.lon_deg);
                [n, e, o.alt_msl_m - home.alt_msl_m]
            }
            None => home.local_ned_m,
        }
    }

    /// The answer to MAV_CMD_EXTERNAL_POSITION_ESTIMATE: logged, never escalated (a
    /// one-shot reset the ODOMETRY stream does not depend on; ArduPilot refuses it
    /// unless its EKF is dead-reckoning, PX4 may not know it).
    fn position_estimate_ack(&mut self, ack: &CommandAck) {
        match ack.result {
            CommandResult::Accepted => {
                self.stats.position_estimates_accepted += 1;
                tracing::info!("EXTERNAL_POSITION_ESTIMATE accepted");
            }
            CommandResult::InProgress => {}
            r => tracing::info!(
                result = r.name(),
                "EXTERNAL_POSITION_ESTIMATE not accepted (the ODOMETRY stream goes on)"
            ),
        }
    }

    /// A command addressed to the companion (see the module doc's "Operator
    /// command" section): MAV_CMD_SET_EKF_SOURCE_SET(1) re-admits GNSS through the
    /// brain (ACCEPTED after a rollback, DENIED before one), 42007 with another
    /// source set is DENIED, any other command UNSUPPORTED; the COMMAND_ACK goes
    /// to the sender.
    fn companion_command(
        &mut self,
        c: &CompanionCommand,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        self.stats.companion_commands += 1;
        let result = if c.is_resume_gnss() {
            if self.brain.resume_gnss(self.vehicle_us) {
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

    /// One received frame (or one record of a recording) at `now_us`.
    ///
    /// # Errors
    /// [`DaemonError::DecisionLog`] when the decision log cannot be written.
    pub fn on_frame(
        &mut self,
        now_us: u64,
        frame: &impl Inbound,
        out: &mut Outbox,
    ) -> Result<(), DaemonError> {
        self.stats.frames += 1;
        self.advance(now_us, out)?;
        let telemetry = match self.decoder.decode(frame.header(), frame.message()) {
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
        if let Some(stream) = stream_of(&telemetry) {
            // The data answers its request if the ack was lost: the next request
            // goes now, not after the ack timeouts (start-up on a lossy link).
            if let Some(cmd) = self.requests.sent(stream)
                && let Some(done) = self.tracker.as_mut().and_then(|t| t.answered(now_us, &cmd))
            {
                self.completed(now_us, &done, out)?;
                self.submit_pending(now_us, out)?;
            }
            self.requests.on_message(stream);
        }
        match &telemetry {
            Telemetry::Heartbeat(hb) => {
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
                        // What was not answered is asked for again; a stream that
                        // stopped is asked for again if it stays away; a reboot
                        // during the outage shows in the clock and asks for all.
                        self.recover_streams(now_us);
                        self.submit_pending(now_us, out)?;
                    }
                    _ => {}
                }
            }
            Telemetry::CompanionCommand(c) => {
                return self.companion_command(c, out);
            }
            Telemetry::TimesyncRequest(r) => {
                let Some((fix_us, at_us)) = self.last_fix_us else {
                    self.stats.timesyncs_unanswered += 1;
                    return Ok(());
                };
                self.stats.timesyncs_answered += 1;
                let ours_us = fix_us.saturating_add(now_us.saturating_sub(at_us));
                let tc1_ns = i64::try_from(ours_us.saturating_mul(1_000)).unwrap_or(i64::MAX);
                out.timesync_response(r, tc1_ns);
                return Ok(());
            }
            Telemetry::CommandAck(ack) if ack.command_id == MAV_CMD_EXTERNAL_POSITION_ESTIMATE => {
                self.position_estimate_ack(ack);
                return Ok(());
            }
            Telemetry::HomePosition(h) => {
                let moved = self.home.is_some_and(|old| {
                    (old.lat_deg, old.lon_deg, old.alt_msl_m, old.local_ned_m)
                        != (h.lat_deg, h.lon_deg, h.alt_msl_m, h.local_ned_m)
                });
                if moved && self.extnav.active {
                    // The estimate's placement moves: a reset for the autopilot.
                    self.extnav.resets = self.extnav.resets.wrapping_add(1);
                }
                self.home = Some(*h);
            }
            Telemetry::GlobalOrigin(o) => {
                if self.origin != Some(*o) && self.extnav.active {
                    self.extnav.resets = self.extnav.resets.wrapping_add(1);
                }
                self.origin = Some(*o);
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
            Telemetry::Imu(_) | Telemetry::Attitude(_) | Telemetry::Baro(_)
                if self.watchdog.state() != LinkState::Connected =>
            {
                self.stats.samples_while_lost += 1;
                return Ok(());
            }
            _ => {}
        }
        let mut telemetry = telemetry;
        if !self.sample_stamp(now_us, &mut telemetry) {
            self.stats.sample_stamps_dropped += 1;
            return Ok(());
        }
        if let Telemetry::GpsRaw(fix) = &mut telemetry {
            // The vehicle's stamp, checked against our own clock: one implausible
            // stamp is dropped alone, a reboot re-synchronises (see `clock`).
            match self.clock.check(fix.time_us, now_us) {
                Stamp::Accept(t_us) => fix.time_us = t_us,
                Stamp::Unstamped => {}
                Stamp::Repeat => {
                    self.stats.repeated_stamps += 1;
                    return Ok(());
                }
                Stamp::Reject => {
                    self.stats.implausible_stamps += 1;
                    tracing::debug!(
                        time_usec = fix.time_us,
                        "GPS_RAW_INT stamp implausible: fix dropped"
                    );
                    return Ok(());
                }
                Stamp::Resync {
                    mapped_us,
                    from_us,
                    to_us,
                } => {
                    self.stats.time_resyncs += 1;
                    fix.time_us = mapped_us;
                    self.log.event(&Event::TimeResync {
                        t_us: mapped_us,
                        from_us,
                        to_us,
                    })?;
                    tracing::warn!(
                        from_us,
                        to_us,
                        "vehicle clock re-synchronised (autopilot reboot?)"
                    );
                    self.text(
                        Severity::Warning,
                        "driftguard: vehicle clock jumped, re-synchronised",
                        out,
                    );
                    // A reboot forgets the stream requests: ask again, now.
                    self.request_streams(now_us);
                    self.submit_pending(now_us, out)?;
                }
            }
            self.vehicle_us = self.vehicle_us.max(fix.time_us);
            if fix.time_us > 0 {
                self.last_fix_us = Some((fix.time_us, now_us));
            }
        }
        let mut bo = std::mem::take(&mut self.scratch);
        bo.clear();
        bo.wanted = self.log.wanted();
        let ticks = self.brain.ticks();
        self.brain.on_telemetry(now_us, &telemetry, &mut bo);
        if self.brain.ticks() > ticks {
            self.last_tick_us = Some(now_us);
            if bo.extnav.is_none() && self.extnav.active {
                self.extnav.active = false;
                tracing::warn!(
                    sent = self.stats.odometry_sent,
                    "ExternalNav stream stopped: the autopilot dead-reckons once its timeout passes"
                );
            }
        }
        let r = self.apply(now_us, &bo, out);
        self.scratch = bo;
        r
    }

    /// An inertial sample's stamp, checked by its message's own clock and mapped
    /// (like the fixes': one implausible stamp dropped alone, a reboot re-synchronised);
    /// false when the sample must be dropped (implausible, a repeat, or unstamped).
    /// Other telemetry passes untouched.
    fn sample_stamp(&mut self, now_us: u64, telemetry: &mut Telemetry) -> bool {
        let (slot, time_us) = match telemetry {
            Telemetry::Imu(i) => (
                match i.source {
                    ImuSource::HighresImu => 0,
                    ImuSource::ScaledImu => 1,
                    ImuSource::RawImu => 2,
                },
                &mut i.time_us,
            ),
            Telemetry::Attitude(a) => (3, &mut a.time_us),
            Telemetry::Baro(b) => (4, &mut b.time_us),
            _ => return true,
        };
        let Some(clock) = self.sample_clocks.get_mut(slot) else {
            return false;
        };
        match clock.check(*time_us, now_us) {
            Stamp::Accept(t) | Stamp::Resync { mapped_us: t, .. } => {
                *time_us = t;
                true
            }
            Stamp::Unstamped | Stamp::Reject | Stamp::Repeat => false,
        }
    }

    /// The 1 Hz timer at `now_us`: our HEARTBEAT and GNSS_INTEGRITY (nothing before
    /// the vehicle is known: our system id is the vehicle's).
    ///
    /// # Errors
    /// As [`Core::on_frame`].
    pub fn on_timer(&mut self, now_us: u64, out: &mut Outbox) -> Result<(), DaemonError> {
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
    fn ticking(&self, now_us: u64) -> bool {
        self.last_tick_us
            .is_some_and(|t| now_us.saturating_sub(t) <= self.cfg.heartbeat_timeout_us)
    }

    /// GNSS_INTEGRITY's verdict: a latched alarm is reported whatever the link does;
    /// otherwise the brain's verdict only while it ticks (never NOT_SPOOFED for a
    /// vehicle the monitor cannot see).
    fn integrity(&self, now_us: u64) -> SpoofingState {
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
    fn say_monitoring(&mut self, now_us: u64, out: &mut Outbox) -> Result<(), DaemonError> {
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
    pub fn on_shutdown(&mut self, now_us: u64, out: &mut Outbox) -> Result<(), DaemonError> {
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
        self.core
            .on_frame(record.now_us, record.entry, &mut self.out)?;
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
pub fn replay_into<R: std::io::Read, B: Brain>(
    reader: &mut TlogReader<R>,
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
        mode: Mode::Watch,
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
        commands: CommandConfig::default(),
        response_text: "alarm".to_owned(),
        passive: false,
    };
    adjust(&mut cfg);
    let log = DecisionLog::new(
        Box::new(log.clone()),
        crate::monitor::decision_log::LogLevel::Event,
    );
    Core::new(cfg, brain, log).unwrap_or_else(|e| unreachable!("{e}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::peer::SyntheticAutopilot;
    use crate::monitor::decision_log::Shared;

    /// A brain that counts what it is given.
    #[derive(Debug, Default)]
    struct Counting {
        telemetry: u64,
        link: Vec<LinkState>,
        fix_times_us: Vec<u64>,
    }

    impl Brain for Counting {
        fn describe(&self) -> String {
            "counting".to_owned()
        }
        fn on_telemetry(&mut self, _now_us: u64, t: &Telemetry, _out: &mut BrainOutput) {
            self.telemetry += 1;
            if let Telemetry::GpsRaw(f) = t {
                self.fix_times_us.push(f.time_us);
            }
        }
        fn on_command_outcome(&mut self, _now_us: u64, _c: &Completion, _out: &mut BrainOutput) {}
        fn on_link_state(&mut self, _now_us: u64, state: LinkState) {
            self.link.push(state);
        }
        fn spoofing_state(&self) -> SpoofingState {
            SpoofingState::NotSpoofed
        }
        fn ticks(&self) -> u64 {
            0
        }
    }

    /// A core around [`Counting`] for the first autopilot heard, asking for
    /// GLOBAL_POSITION_INT too and not for SCALED_PRESSURE.
    fn core(log: &Shared) -> Core<Counting> {
        test_core(Counting::default(), log, |cfg| {
            cfg.target = TargetSystem::FirstAutopilot;
            cfg.streams.global_position_int_us = Some(200_000);
            cfg.streams.scaled_pressure_us = None;
        })
    }

    #[test]
    fn silent_before_the_vehicle_is_heard_then_asks_for_its_streams() {
        let log = Shared::default();
        let mut c = core(&log);
        let mut out = Outbox::default();
        c.on_timer(0, &mut out).unwrap_or_default();
        assert!(
            out.is_empty(),
            "nothing is sent before the vehicle is known"
        );
        let ap = SyntheticAutopilot { system_id: 7 };
        c.on_frame(10, &ap.heartbeat(4), &mut out)
            .unwrap_or_default();
        assert_eq!(c.system_id(), Some(7));
        assert_eq!(c.link_state(), LinkState::Connected);
        assert!(
            log.text()
                .contains(r#""event":"connected","t_us":0,"system_id":7"#)
        );
        // One SET_MESSAGE_INTERVAL and one REQUEST_MESSAGE in flight at once.
        let mut want = Outbox::default();
        want.command_long(
            Target::autopilot(7),
            &Stream::GlobalPositionInt.at_interval(200_000),
            0,
        );
        want.command_long(
            Target::autopilot(7),
            &Stream::HomePosition.request_once(),
            0,
        );
        assert_eq!(out, want);
        assert_eq!(c.brain().link, [LinkState::Connected]);
    }

    #[test]
    fn a_heartbeat_timeout_is_link_lost_and_reported() {
        let log = Shared::default();
        let mut c = core(&log);
        let mut out = Outbox::default();
        let ap = SyntheticAutopilot { system_id: 1 };
        c.on_frame(0, &ap.heartbeat(4), &mut out)
            .unwrap_or_default();
        out.clear();
        c.on_timer(4_000_000, &mut out).unwrap_or_default();
        assert_eq!(c.link_state(), LinkState::Lost);
        assert!(
            log.text().contains(r#""event":"link_lost""#),
            "{}",
            log.text()
        );
        let mut want = Outbox::default();
        want.heartbeat();
        assert!(
            want.statustext(
                Severity::Warning,
                "driftguard: link lost, detectors paused",
                1
            )
            .is_ok()
        );
        // The unanswered stream requests are not resent into a lost link (they go
        // again when it returns).
        want.gnss_integrity(0, SpoofingState::Unknown);
        assert_eq!(
            out, want,
            "our heartbeat, the warning, then integrity unknown"
        );
        assert_eq!(c.brain().link, [LinkState::Connected, LinkState::Lost]);
    }

    #[test]
    fn other_systems_are_counted_not_served() {
        let log = Shared::default();
        let mut c = core(&log);
        let mut out = Outbox::default();
        let ap = SyntheticAutopilot { system_id: 1 };
        let stranger = SyntheticAutopilot { system_id: 42 };
        c.on_frame(0, &ap.heartbeat(4), &mut out)
            .unwrap_or_default();
        let before = c.brain().telemetry;
        c.on_frame(1, &stranger.home_position(1, 2, 3), &mut out)
            .unwrap_or_default();
        assert_eq!(c.stats().other_system, 1);
        assert_eq!(c.brain().telemetry, before);
    }

    #[test]
    fn one_poisoned_stamp_is_dropped_alone() {
        // Defect: one GPS_RAW_INT with time_usec 0 or 2^64-1 made every later tick
        // `time_backwards`; now it is dropped and the stream ticks on.
        let log = Shared::default();
        let mut c = core(&log);
        let mut out = Outbox::default();
        let ap = SyntheticAutopilot { system_id: 1 };
        c.on_frame(0, &ap.heartbeat(4), &mut out)
            .unwrap_or_default();
        let fix = |t| ap.gps_fix_3d(t, 473_977_420, 85_455_940, 508_000);
        let mut now = 0;
        for (i, stamp) in [1_000_000, 1_200_000, 0, 1_400_000, u64::MAX, 1_600_000]
            .into_iter()
            .enumerate()
        {
            now = 1_000 * i as u64;
            c.on_frame(now, &fix(stamp), &mut out).unwrap_or_default();
        }
        assert_eq!(
            c.brain().fix_times_us,
            [1_000_000, 1_200_000, 1_400_000, 1_600_000]
        );
        assert_eq!(c.stats().implausible_stamps, 2);
        c.on_timer(now, &mut out).unwrap_or_default();
        c.finish().unwrap_or_default();
        assert!(
            log.text().contains(r#""event":"shutdown","t_us":1600000"#),
            "{}",
            log.text()
        );
    }

    #[test]
    fn an_autopilot_reboot_resyncs_and_time_runs_on() {
        let log = Shared::default();
        let mut c = core(&log);
        let mut out = Outbox::default();
        let ap = SyntheticAutopilot { system_id: 1 };
        c.on_frame(0, &ap.heartbeat(4), &mut out)
            .unwrap_or_default();
        let fix = |t| ap.gps_fix_3d(t, 473_977_420, 85_455_940, 508_000);
        let mut now = 0;
        for k in 0..10 {
            now = k * 200_000;
            c.on_frame(now, &fix(100_000_000 + k * 200_000), &mut out)
                .unwrap_or_default();
        }
        // Reboot: boot time restarts at 1 s.
        for k in 0..5 {
            now += 200_000;
            c.on_frame(now, &ap.heartbeat(4), &mut out)
                .unwrap_or_default();
            c.on_frame(now, &fix(1_000_000 + k * 200_000), &mut out)
                .unwrap_or_default();
        }
        let t = &c.brain().fix_times_us;
        assert_eq!(t.len(), 10 + 3, "two stamps rejected, then the re-sync");
        assert!(t.windows(2).all(|w| w[1] == w[0] + 200_000), "{t:?}");
        assert_eq!(c.stats().time_resyncs, 1);
        assert!(
            log.text().contains(r#""event":"time_resync""#),
            "{}",
            log.text()
        );
    }

    /// `cmd` is among the COMMAND_LONGs queued in `out` (first transmission).
    fn asked(out: &Outbox, cmd: Command) -> bool {
        let mut w = Outbox::default();
        w.command_long(Target::autopilot(1), &cmd, 0);
        out.iter().any(|m| *m == w[0])
    }

    /// A brain that ticks on every fix.
    #[derive(Debug, Default)]
    struct Ticking {
        ticks: u64,
    }

    impl Brain for Ticking {
        fn describe(&self) -> String {
            "ticking".to_owned()
        }
        fn on_telemetry(&mut self, _now_us: u64, t: &Telemetry, _out: &mut BrainOutput) {
            if matches!(t, Telemetry::GpsRaw(_)) {
                self.ticks += 1;
            }
        }
        fn on_command_outcome(&mut self, _now_us: u64, _c: &Completion, _out: &mut BrainOutput) {}
        fn on_link_state(&mut self, _now_us: u64, _state: LinkState) {}
        fn spoofing_state(&self) -> SpoofingState {
            SpoofingState::NotSpoofed
        }
        fn ticks(&self) -> u64 {
            self.ticks
        }
    }

    #[test]
    fn inertial_streams_are_asked_for_before_the_tick_clock_and_again_after_a_link_loss() {
        use crate::link::vocab::CommandResult::Accepted;
        let log = Shared::default();
        let mut c = test_core(Ticking::default(), &log, |_| {});
        let ap = SyntheticAutopilot { system_id: 1 };
        let gps = Stream::GpsRawInt.at_interval(200_000);
        let hi = Stream::HighresImu.at_interval(20_000);
        let att = Stream::Attitude.at_interval(20_000);
        let baro = Stream::ScaledPressure.at_interval(20_000);
        let mut out = Outbox::default();
        c.on_frame(0, &ap.heartbeat(4), &mut out)
            .unwrap_or_default();
        assert!(asked(&out, hi) && asked(&out, Stream::HomePosition.request_once()));
        assert!(
            !asked(&out, gps),
            "the inertial streams first: one SET_MESSAGE_INTERVAL at a time"
        );
        c.on_frame(
            1,
            &ap.command_ack(&Stream::HomePosition.request_once(), Accepted),
            &mut out,
        )
        .unwrap_or_default();
        // Each ack lets the next SET_MESSAGE_INTERVAL go: ATTITUDE,
        // SCALED_PRESSURE, then GPS_RAW_INT (the tick's clock) last.
        let mut now = 0;
        for (answered, next) in [(hi, att), (att, baro), (baro, gps)] {
            now += 10_000;
            out.clear();
            c.on_frame(now, &ap.command_ack(&answered, Accepted), &mut out)
                .unwrap_or_default();
            assert!(asked(&out, next), "{next:?} after {answered:?}");
        }
        now += 10_000;
        c.on_frame(now, &ap.command_ack(&gps, Accepted), &mut out)
            .unwrap_or_default();
        // Link lost, then back: everything is asked for again, the IMU included.
        c.on_timer(4_000_000, &mut out).unwrap_or_default();
        assert_eq!(c.link_state(), LinkState::Lost);
        out.clear();
        c.on_frame(5_000_000, &ap.heartbeat(4), &mut out)
            .unwrap_or_default();
        assert!(
            asked(&out, hi),
            "re-requested after the link loss: {out:?} {}",
            log.text()
        );
        for (answered, next) in [(hi, att), (att, baro), (baro, gps)] {
            out.clear();
            c.on_frame(5_010_000, &ap.command_ack(&answered, Accepted), &mut out)
                .unwrap_or_default();
            assert!(
                asked(&out, next),
                "{next:?} after {answered:?}, after the link loss"
            );
        }
    }

    #[test]
    fn a_stream_request_whose_ack_is_lost_is_answered_by_its_data() {
        use crate::link::vocab::CommandResult::Accepted;
        let log = Shared::default();
        let mut c = test_core(Ticking::default(), &log, |_| {});
        let ap = SyntheticAutopilot { system_id: 1 };
        let hi = Stream::HighresImu.at_interval(20_000);
        let att = Stream::Attitude.at_interval(20_000);
        let mut out = Outbox::default();
        c.on_frame(0, &ap.heartbeat(4), &mut out)
            .unwrap_or_default();
        assert!(asked(&out, hi));
        // Its ack is lost, its data comes: the next request goes now, not after the
        // ack timeout, and the log says how it was answered.
        out.clear();
        c.on_frame(20_000, &ap.highres_imu(20_000, [0.0, 0.0, -9.8]), &mut out)
            .unwrap_or_default();
        assert!(asked(&out, att), "{out:?} {}", log.text());
        assert!(
            log.text().contains(
                r#""command":"SET_MESSAGE_INTERVAL(105, 20000 us)","outcome":"streaming","attempts":1"#
            ),
            "{}",
            log.text()
        );
        // Acked first (the usual order), the data answers nothing more.
        out.clear();
        c.on_frame(30_000, &ap.command_ack(&att, Accepted), &mut out)
            .unwrap_or_default();
        c.on_frame(40_000, &ap.attitude(40, [0.0, 0.0, 0.0]), &mut out)
            .unwrap_or_default();
        assert_eq!(log.text().matches(r#""outcome":"streaming""#).count(), 1);
        assert!(
            log.text()
                .contains(r#""command":"SET_MESSAGE_INTERVAL(30, 20000 us)","outcome":"accepted""#),
            "{}",
            log.text()
        );
    }

    #[test]
    fn inertial_streams_are_asked_for_again_after_an_autopilot_reboot() {
        use crate::link::vocab::CommandResult::Accepted;
        let log = Shared::default();
        let mut c = test_core(Ticking::default(), &log, |_| {});
        let ap = SyntheticAutopilot { system_id: 1 };
        let gps = Stream::GpsRawInt.at_interval(200_000);
        let hi = Stream::HighresImu.at_interval(20_000);
        let mut out = Outbox::default();
        c.on_frame(0, &ap.heartbeat(4), &mut out)
            .unwrap_or_default();
        let home = Stream::HomePosition.request_once();
        let mut now = 0;
        for cmd in [
            home,
            hi,
            Stream::Attitude.at_interval(20_000),
            Stream::ScaledPressure.at_interval(20_000),
            gps,
        ] {
            now += 1_000;
            c.on_frame(now, &ap.command_ack(&cmd, Accepted), &mut out)
                .unwrap_or_default();
        }
        c.on_frame(now, &ap.home_position(1, 2, 3), &mut out)
            .unwrap_or_default();
        let fix = |t| ap.gps_fix_3d(t, 473_977_420, 85_455_940, 508_000);
        for k in 0..10 {
            now = 10_000 + k * 200_000;
            c.on_frame(now, &fix(100_000_000 + k * 200_000), &mut out)
                .unwrap_or_default();
        }
        // Reboot: boot time restarts at 1 s; the third consistent stamp re-syncs.
        out.clear();
        for k in 0..3 {
            now += 200_000;
            c.on_frame(now, &ap.heartbeat(4), &mut out)
                .unwrap_or_default();
            c.on_frame(now, &fix(1_000_000 + k * 200_000), &mut out)
                .unwrap_or_default();
        }
        assert_eq!(c.stats().time_resyncs, 1);
        assert!(asked(&out, hi), "the IMU asked again after the reboot");
        for cmd in [
            hi,
            Stream::Attitude.at_interval(20_000),
            Stream::ScaledPressure.at_interval(20_000),
        ] {
            out.clear();
            c.on_frame(now + 1_000, &ap.command_ack(&cmd, Accepted), &mut out)
                .unwrap_or_default();
        }
        assert!(asked(&out, gps), "and then GPS_RAW_INT");
    }

    #[test]
    fn refused_or_silent_inertial_streams_never_stop_the_ticks() {
        use crate::link::vocab::CommandResult::{Accepted, Denied, Unsupported};
        let log = Shared::default();
        let mut c = test_core(Ticking::default(), &log, |_| {});
        let ap = SyntheticAutopilot { system_id: 1 };
        let mut out = Outbox::default();
        c.on_frame(0, &ap.heartbeat(4), &mut out)
            .unwrap_or_default();
        let gps = Stream::GpsRawInt.at_interval(200_000);
        let answers = [
            (Stream::HighresImu.at_interval(20_000), Unsupported),
            (Stream::Attitude.at_interval(20_000), Accepted),
            (Stream::ScaledPressure.at_interval(20_000), Denied),
            (gps, Accepted),
            (Stream::ScaledImu.at_interval(20_000), Unsupported),
            (Stream::RawImu.at_interval(20_000), Unsupported),
        ];
        let mut now = 0;
        for (cmd, result) in answers {
            now += 10_000;
            assert!(asked(&out, cmd), "{cmd:?} asked");
            out.clear();
            c.on_frame(now, &ap.command_ack(&cmd, result), &mut out)
                .unwrap_or_default();
        }
        c.on_frame(now, &ap.home_position(1, 2, 3), &mut out)
            .unwrap_or_default();
        let mut integrity_unknown = 0;
        for k in 0..100u64 {
            now = 100_000 + k * 200_000;
            out.clear();
            c.on_frame(
                now,
                &ap.gps_fix_3d(1_000_000 + k * 200_000, 1, 2, 3),
                &mut out,
            )
            .unwrap_or_default();
            if k % 5 == 0 {
                c.on_frame(now, &ap.heartbeat(4), &mut out)
                    .unwrap_or_default();
                c.on_timer(now, &mut out).unwrap_or_default();
                let mut want = Outbox::default();
                want.gnss_integrity(0, SpoofingState::Unknown);
                integrity_unknown += usize::from(out.iter().any(|m| *m == want[0]));
            }
            // ATTITUDE was accepted but never comes; nothing asks for it again.
            assert!(!asked(&out, Stream::Attitude.at_interval(20_000)));
        }
        assert_eq!(c.brain().ticks(), 100);
        assert_eq!(integrity_unknown, 0, "never UNKNOWN for want of the IMU");
        let text = log.text();
        assert!(!text.contains("not_monitoring"), "{text}");
        assert!(
            text.contains(
                r#""command":"SET_MESSAGE_INTERVAL(105, 20000 us)","outcome":"unsupported""#
            ),
            "{text}"
        );
    }

    #[test]
    fn samples_reach_the_monitor_and_ins_unavailable_is_logged_once() {
        let cfg = crate::daemon::BrainConfig {
            mode: Mode::Watch,
            model_dir: None,
            goal_enu_m: None,
            obstacle_radius_m: 10.0,
            detector: crate::monitor::DetectorOverrides::default(),
            response: crate::monitor::Policy::alarm_only(),
        };
        let brain = crate::daemon::TickBrain::from_config(&cfg)
            .unwrap_or_else(|e| unreachable!("{e}"))
            .with_home_from_first_fix(true);
        let log = Shared::default();
        let mut c = test_core(brain, &log, |cfg| cfg.passive = true);
        let ap = SyntheticAutopilot { system_id: 1 };
        let mut out = Outbox::default();
        c.on_frame(0, &ap.heartbeat(4), &mut out)
            .unwrap_or_default();
        let mut names = Vec::new();
        let mut texts = Vec::new();
        for k in 1..=20u64 {
            let fix_us = 1_000_000 + k * 200_000;
            for j in 0..10u64 {
                let t_us = fix_us - 180_000 + j * 20_000;
                let now = t_us - 1_000_000;
                c.on_frame(now, &ap.highres_imu(t_us, [0.0, 0.0, -9.81]), &mut out)
                    .unwrap_or_default();
                c.on_frame(
                    now,
                    &ap.attitude((t_us / 1_000) as u32, [0.0, 0.0, 1.0]),
                    &mut out,
                )
                .unwrap_or_default();
                c.on_frame(
                    now,
                    &ap.scaled_pressure((t_us / 1_000) as u32, 1_000.0),
                    &mut out,
                )
                .unwrap_or_default();
            }
            // A stray IMU stamp is dropped by the IMU's own clock, never the fixes'.
            c.on_frame(
                fix_us - 1_000_000,
                &ap.highres_imu(u64::MAX, [0.0; 3]),
                &mut out,
            )
            .unwrap_or_default();
            out.clear();
            if k % 5 == 0 {
                c.on_frame(fix_us - 1_000_000, &ap.heartbeat(4), &mut out)
                    .unwrap_or_default();
            }
            c.on_frame(
                fix_us - 1_000_000,
                &ap.gps_fix_3d(fix_us, 473_977_420, 85_455_940, 508_000),
                &mut out,
            )
            .unwrap_or_default();
            names.extend(out.named_values().into_iter().map(|(n, _)| n));
            texts.extend(out.texts());
        }
        assert_eq!(c.brain().ticks(), 20);
        assert_eq!(c.stats().sample_stamps_dropped, 20);
        let s = c.brain().inertial_stats();
        // The decoder reports the step back from 2^64-1 once: the good sample after
        // each stray stamp goes with it (19 of 200).
        assert_eq!((s.imu_pushed, s.baro_pushed, s.imu_unpaired), (181, 200, 0));
        assert!(names.iter().any(|n| n == "q") && names.iter().any(|n| n == "tick"));
        // Today's monitor never makes the check available (the stub): said once, no
        // `ins` value. When it lands, this line changes with it.
        let text = log.text();
        assert_eq!(
            text.matches(r#""event":"ins_unavailable""#).count(),
            1,
            "{text}"
        );
        assert_eq!(
            text.matches(r#""event":"ins_available""#).count(),
            0,
            "{text}"
        );
        assert!(!names.iter().any(|n| n == "ins"), "{names:?}");
        assert_eq!(
            texts
                .iter()
                .filter(|t| t.starts_with("driftguard: ins unavailable: "))
                .count(),
            1,
            "{texts:?}"
        );
    }

    /// A scripted brain whose rollback has (or has not) happened.
    #[derive(Debug, Default)]
    struct Rollback {
        rolled_back: bool,
        resumed: u64,
    }

    impl Brain for Rollback {
        fn describe(&self) -> String {
            "rollback".to_owned()
        }
        fn on_telemetry(&mut self, _now_us: u64, _t: &Telemetry, _out: &mut BrainOutput) {}
        fn on_command_outcome(&mut self, _now_us: u64, _c: &Completion, _out: &mut BrainOutput) {}
        fn on_link_state(&mut self, _now_us: u64, _state: LinkState) {}
        fn resume_gnss(&mut self, _now_us: u64) -> bool {
            if self.rolled_back {
                self.resumed += 1;
            }
            self.rolled_back
        }
        fn spoofing_state(&self) -> SpoofingState {
            SpoofingState::Detected
        }
        fn ticks(&self) -> u64 {
            0
        }
    }

    const RESUME: Command = Command::SetEkfSourceSet { set: 1 };

    fn companion(system_id: u8) -> Target {
        Target {
            system_id,
            component_id: crate::link::vocab::COMPANION_COMPONENT_ID,
        }
    }

    /// A connected core around `brain` (system 1); the connection's traffic dropped.
    fn connected<B: Brain>(brain: B, log: &Shared) -> Core<B> {
        let mut c = test_core(brain, log, |_| {});
        let mut out = Outbox::default();
        c.on_frame(
            0,
            &SyntheticAutopilot { system_id: 1 }.heartbeat(4),
            &mut out,
        )
        .unwrap_or_default();
        c
    }

    #[test]
    fn a_timesync_request_of_the_vehicle_is_answered_on_the_fixes_clock() {
        fn answer<B: Brain>(
            c: &mut Core<B>,
            now_us: u64,
            frame: impl Inbound,
        ) -> Vec<(i64, i64, u8, u8)> {
            let mut out = Outbox::default();
            c.on_frame(now_us, &frame, &mut out).unwrap_or_default();
            out.timesyncs()
        }
        let log = Shared::default();
        let mut c = test_core(Ticking::default(), &log, |_| {});
        let ap = SyntheticAutopilot { system_id: 1 };
        let broadcast = Target {
            system_id: 0,
            component_id: 0,
        };
        let ts1 = 123_456_789_012;
        answer(&mut c, 0, ap.heartbeat(4));
        // No fix yet: no clock to answer on.
        assert!(answer(&mut c, 100, ap.timesync(0, ts1, broadcast)).is_empty());
        assert_eq!(c.stats().timesyncs_unanswered, 1);
        // A fix stamped 7 s (vehicle boot time) arrives at monitor time 1 s.
        let fix = ap.gps_fix_3d(7_000_000, 473_977_420, 85_455_940, 508_000);
        answer(&mut c, 1_000_000, fix);
        assert_eq!(c.brain().ticks, 1);
        // Broadcast and to us, 0.25 s later: tc1 = 7.25 s in ns, ts1 mirrored, to
        // the requester.
        assert_eq!(
            answer(&mut c, 1_250_000, ap.timesync(0, ts1, broadcast)),
            [(7_250_000_000, ts1, 1, 1)]
        );
        assert_eq!(
            answer(&mut c, 1_500_000, ap.timesync(0, ts1 + 1, companion(1))),
            [(7_500_000_000, ts1 + 1, 1, 1)]
        );
        // Not requests to us: a response (tc1 ≠ 0), a request to the autopilot or
        // to another system's companion, a request from another system.
        let stranger = SyntheticAutopilot { system_id: 2 };
        for frame in [
            ap.timesync(42, ts1, broadcast),
            ap.timesync(0, ts1, Target::autopilot(1)),
            ap.timesync(0, ts1, companion(2)),
            stranger.timesync(0, ts1, broadcast),
        ] {
            assert!(answer(&mut c, 1_600_000, frame).is_empty());
        }
        assert_eq!(c.stats().timesyncs_answered, 2);
        assert_eq!(c.brain().ticks, 1, "a request is not a tick");
    }

    #[test]
    fn resume_gnss_before_a_rollback_is_denied_and_changes_nothing() {
        let log = Shared::default();
        let mut c = connected(Rollback::default(), &log);
        let ap = SyntheticAutopilot { system_id: 1 };
        let before = log.text();
        let mut out = Outbox::default();
        c.on_frame(
            1_000,
            &ap.routed_command(255, 190, companion(1), &RESUME),
            &mut out,
        )
        .unwrap_or_default();
        assert_eq!(
            out.command_acks(),
            [(42_007, CommandResult::Denied, 255, 190)],
            "DENIED, to the sender"
        );
        assert_eq!(out.len(), 1, "nothing but the ack: {:?}", &*out);
        assert_eq!(log.text(), before, "nothing logged");
        assert_eq!(c.brain().resumed, 0);
        let s = c.stats();
        assert_eq!((s.companion_commands, s.gnss_resumes), (1, 0));
        // Another source set, another command to us: DENIED, UNSUPPORTED.
        out.clear();
        let set2 = Command::SetEkfSourceSet { set: 2 };
        c.on_frame(
            1_000,
            &ap.routed_command(255, 190, companion(1), &set2),
            &mut out,
        )
        .unwrap_or_default();
        let rtl = Command::SetMode(crate::link::vocab::CopterMode::Rtl);
        c.on_frame(
            1_000,
            &ap.routed_command(255, 190, companion(1), &rtl),
            &mut out,
        )
        .unwrap_or_default();
        assert_eq!(
            out.command_acks(),
            [
                (42_007, CommandResult::Denied, 255, 190),
                (rtl.command_id(), CommandResult::Unsupported, 255, 190)
            ]
        );
    }

    #[test]
    fn resume_gnss_after_the_rollback_is_accepted_logged_and_said() {
        let log = Shared::default();
        let brain = Rollback {
            rolled_back: true,
            resumed: 0,
        };
        let mut c = connected(brain, &log);
        let ap = SyntheticAutopilot { system_id: 1 };
        let mut out = Outbox::default();
        c.on_frame(
            1_000,
            &ap.routed_command(255, 190, companion(1), &RESUME),
            &mut out,
        )
        .unwrap_or_default();
        assert_eq!(
            out.command_acks(),
            [(42_007, CommandResult::Accepted, 255, 190)]
        );
        assert_eq!(
            out.texts(),
            ["driftguard: GNSS re-admitted by operator command"]
        );
        assert_eq!(c.brain().resumed, 1);
        assert!(
            log.text().contains(
                r#"{"event":"gnss_resumed","t_us":0,"system_id":255,"component_id":190}"#
            ),
            "{}",
            log.text()
        );
        assert_eq!(c.stats().gnss_resumes, 1);
        // The autopilot itself may send it too (its own routing, component 1).
        out.clear();
        c.on_frame(
            2_000,
            &ap.routed_command(1, 1, companion(1), &RESUME),
            &mut out,
        )
        .unwrap_or_default();
        assert_eq!(
            out.command_acks(),
            [(42_007, CommandResult::Accepted, 1, 1)]
        );
    }

    #[test]
    fn resume_gnss_to_the_autopilot_or_another_system_is_not_ours() {
        let log = Shared::default();
        let brain = Rollback {
            rolled_back: true,
            resumed: 0,
        };
        let mut c = connected(brain, &log);
        let ap = SyntheticAutopilot { system_id: 1 };
        let before = log.text();
        let mut out = Outbox::default();
        for (sender, target) in [
            ((255, 190), Target::autopilot(1)),
            ((255, 190), companion(2)),
            ((255, 190), Target::autopilot(0)),
            ((1, 1), Target::autopilot(1)),
            ((1, 1), companion(2)),
        ] {
            c.on_frame(
                1_000,
                &ap.routed_command(sender.0, sender.1, target, &RESUME),
                &mut out,
            )
            .unwrap_or_default();
        }
        assert!(out.command_acks().is_empty(), "{:?}", &*out);
        assert!(out.is_empty(), "{:?}", &*out);
        assert_eq!(c.brain().resumed, 0);
        assert_eq!(log.text(), before);
        assert_eq!(c.stats().companion_commands, 0);
    }
}
