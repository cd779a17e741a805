//! The decision log: JSON lines for machines (eval, tests, analysts), flushed as each
//! line is written so a crash loses at most the line being written.
//!
//! Two kinds of line, both one JSON object with a stable field order:
//! - the tick's decision (written by the tick as a string, passed through verbatim):
//!   every tick at [`LogLevel::Tick`], only ticks that carry an event (first alarm,
//!   response action) at [`LogLevel::Event`] (the default);
//! - the daemon's own [`Event`]s (`{"event":"link_lost","t_us":…,…}`), always.
//!
//! Files: the live monitor appends ([`DecisionLog::create`]): a restart adds a new
//! session (its `started` line first) after the old one, never truncates it;
//! `replay` writes a fresh file ([`DecisionLog::create_truncating`]).
//!
//! Time: `t_us` is the vehicle's time ([`VehicleUs`]: GPS_RAW_INT.time_usec of the
//! latest fix, mapped across a reboot) in every line, serialised as the bare number; wall-clock times live in the `--record` tlog.
//!
//! Determinism: every field is a function of the records of the
//! session (their times included), never of the wall clock at write time, so replaying
//! a `--record` tlog writes the same bytes ([`crate::cli::replay`]), and a lockstep
//! rehearsal writes the same bytes for the same seed.

use std::io::{self, Write};

use serde::Serialize;
use thiserror::Error;

use crate::time::VehicleUs;

/// Which ticks get a decision line (`decision_log.level` in the config).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogLevel {
    /// Only ticks with an event (alarm, response, link state change) and the events.
    Event,
    /// Every tick (debug).
    Tick,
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

/// Writing the decision log failed.
#[derive(Debug, Error)]
pub enum DecisionLogError {
    /// The file cannot be opened (appending) or created.
    #[error("decision log {path}: cannot open: {source}")]
    Create {
        /// The file.
        path: String,
        /// The I/O error.
        #[source]
        source: io::Error,
    },
    /// Writing or flushing failed.
    #[error("decision log: write failed: {0}")]
    Write(#[from] io::Error),
    /// An event could not be serialised (not expected: plain data).
    #[error("decision log: cannot serialise an event: {0}")]
    Serialize(String),
}

/// A daemon event (the tick's decisions are the other kind of line).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    /// The session's configuration (first line; no time: a replay writes it too).
    Started {
        /// `fly` / `watch`.
        mode: String,
        /// Response policy as configured.
        response: String,
        /// Model description.
        model: String,
    },
    /// A restarted monitor restored the alarm a previous process latched (the
    /// state file): written right after `started`; no time (none is known yet).
    RestoredAlarm {
        /// Vehicle time of the original latching fix (µs, the previous session's).
        first_alarm_us: VehicleUs,
        /// The response state restored (`waiting`, `done`, `exhausted`, …).
        response: String,
        /// The state file it came from.
        state_file: String,
    },
    /// The first autopilot heartbeat of the target system.
    Connected {
        /// Vehicle time (µs).
        t_us: VehicleUs,
        /// The vehicle's system id (ours too).
        system_id: u8,
    },
    /// No heartbeat for the timeout: detectors paused (not reset).
    LinkLost {
        /// Vehicle time (µs).
        t_us: VehicleUs,
        /// Time since the last heartbeat (µs).
        silent_us: u64,
    },
    /// A heartbeat after a loss.
    LinkRecovered {
        /// Vehicle time (µs).
        t_us: VehicleUs,
        /// Gap between the heartbeats (µs).
        outage_us: u64,
    },
    /// The vehicle's clock moved for good (an autopilot reboot, a GNSS-time step):
    /// the tick's time continues, mapped, with the detectors' state kept.
    TimeResync {
        /// Vehicle time (µs, mapped: continues the previous events' `t_us`).
        t_us: VehicleUs,
        /// The last accepted GPS_RAW_INT.time_usec before the move.
        from_us: VehicleUs,
        /// The stamp the clock re-synchronised on.
        to_us: VehicleUs,
    },
    /// The monitor cannot tick (no home, no fixes): GNSS_INTEGRITY says unknown.
    NotMonitoring {
        /// Vehicle time (µs).
        t_us: VehicleUs,
        /// Why, in words.
        reason: String,
    },
    /// Ticking again after [`Event::NotMonitoring`].
    Monitoring {
        /// Vehicle time (µs).
        t_us: VehicleUs,
    },
    /// The inertial check (`ins`) stopped, or cannot start (the first tick
    /// says so): the q-based detectors run on.
    InsUnavailable {
        /// Vehicle time (µs).
        t_us: VehicleUs,
        /// Why, in words (no IMU, IMU too slow, not aligned yet, …).
        reason: String,
    },
    /// The inertial check runs (again).
    InsAvailable {
        /// Vehicle time (µs).
        t_us: VehicleUs,
    },
    /// The operator's command (MAV_CMD_SET_EKF_SOURCE_SET(1) addressed to the
    /// companion) re-admitted GNSS into the companion's filter after the `extnav`
    /// rollback (`Monitor::resume_gnss`).
    GnssResumed {
        /// Vehicle time (µs).
        t_us: VehicleUs,
        /// The command's sender system id (a GCS: 255).
        system_id: u8,
        /// The command's sender component id.
        component_id: u8,
    },
    /// A COMMAND_LONG transmission (first or resend).
    CommandSent {
        /// Vehicle time (µs).
        t_us: VehicleUs,
        /// `SET_EKF_SOURCE_SET(2)`, …
        command: String,
        /// COMMAND_LONG.confirmation (0 first).
        confirmation: u8,
    },
    /// A command could not be submitted (same command already in flight, …).
    CommandRefused {
        /// Vehicle time (µs).
        t_us: VehicleUs,
        /// The command.
        command: String,
        /// Why.
        reason: String,
    },
    /// A command finished.
    CommandOutcome {
        /// Vehicle time (µs).
        t_us: VehicleUs,
        /// The command.
        command: String,
        /// `accepted`, `denied`, `failed`, `unsupported`, `timed_out`; `streaming` for a
        /// stream request answered by its data (its ack lost).
        outcome: String,
        /// Transmissions made.
        attempts: u8,
    },
    /// The autopilot's parameters read at connect, judged for the response policy
    /// (`monitor::readiness`): once per session, live monitor only.
    Readiness {
        /// Vehicle time (µs).
        t_us: VehicleUs,
        /// Every step ready.
        ready: bool,
        /// The summary line (`fallback ready: extnav, ekf-source`).
        summary: String,
        /// One line per finding, in the policy's step order.
        findings: Vec<String>,
    },
    /// A PX4 response step that PX4 has no equivalent for (`mode:BRAKE`): said at the
    /// vehicle's first HEARTBEAT and again when the chain reaches it (it falls to the
    /// next step).
    StepRefused {
        /// Vehicle time (µs).
        t_us: VehicleUs,
        /// The step (`mode:BRAKE`).
        step: String,
        /// Why.
        reason: String,
    },
    /// The vehicle's HEARTBEAT shows the mode an accepted PX4 mode step asked for.
    ModeConfirmed {
        /// Vehicle time (µs).
        t_us: VehicleUs,
        /// The mode (`AUTO.LAND`).
        mode: String,
    },
    /// A parameter request of the response (PX4's EKF2_GPS_CTRL): a read of the value
    /// before, a PARAM_SET of the fallback, or the restore's PARAM_SET.
    ParamSent {
        /// Vehicle time (µs).
        t_us: VehicleUs,
        /// The parameter.
        name: String,
        /// `read`, `fallback` or `restore`.
        purpose: String,
        /// The value set (`None` for a read).
        value: Option<i64>,
        /// Transmission number of this request (1 first).
        attempt: u8,
    },
    /// A parameter request of the response ended.
    ParamOutcome {
        /// Vehicle time (µs).
        t_us: VehicleUs,
        /// The parameter.
        name: String,
        /// `read`, `fallback` or `restore`.
        purpose: String,
        /// `accepted` (PARAM_VALUE with the value asked), `denied` (with another),
        /// `timed_out` (no PARAM_VALUE after every attempt), `read` (the value before).
        outcome: String,
        /// The value the autopilot answered, if it answered.
        value: Option<i64>,
        /// Transmissions made.
        attempts: u8,
    },
    /// The session ended (at its last record).
    Shutdown {
        /// Vehicle time of the last fix (µs).
        t_us: VehicleUs,
        /// Commands still waiting for their ack (abandoned).
        in_flight: Vec<String>,
        /// Ticks run.
        ticks: u64,
    },
}

impl Event {
    /// The event as one JSON line (no newline).
    ///
    /// # Errors
    /// [`DecisionLogError::Serialize`] (not expected for these plain types).
    pub fn to_line(&self) -> Result<String, DecisionLogError> {
        serde_json::to_string(self).map_err(|e| DecisionLogError::Serialize(e.to_string()))
    }
}

/// The JSON-lines writer.
pub struct DecisionLog {
    out: Option<Box<dyn Write + Send>>,
    level: LogLevel,
    lines: u64,
}

impl std::fmt::Debug for DecisionLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DecisionLog")
            .field("enabled", &self.out.is_some())
            .field("level", &self.level)
            .field("lines", &self.lines)
            .finish()
    }
}

impl DecisionLog {
    /// A log that writes nothing (no `--decision-log`).
    #[must_use]
    pub fn disabled() -> Self {
        Self {
            out: None,
            level: LogLevel::Event,
            lines: 0,
        }
    }

    /// A log into `out` at `level`.
    #[must_use]
    pub fn new(out: Box<dyn Write + Send>, level: LogLevel) -> Self {
        Self {
            out: Some(out),
            level,
            lines: 0,
        }
    }

    /// Open `path` for appending, creating it if absent: what `driftguard monitor`
    /// uses, so a restart (systemd `Restart=on-failure` with the same paths) never
    /// loses a line written before. The restarted session's first line is its
    /// `started` event; if the previous process died in the middle of a line (no
    /// newline at the end of the file), a newline is written first so every line of
    /// the file stays one JSON object.
    ///
    /// # Errors
    /// [`DecisionLogError::Create`] naming the path.
    pub fn create(path: &std::path::Path, level: LogLevel) -> Result<Self, DecisionLogError> {
        let create_err = |source| DecisionLogError::Create {
            path: path.display().to_string(),
            source,
        };
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(create_err)?;
        if ends_mid_line(path).map_err(create_err)? {
            file.write_all(b"\n").map_err(create_err)?;
        }
        Ok(Self::new(Box::new(io::BufWriter::new(file)), level))
    }

    /// Create `path` afresh, truncating what it held: for the commands that write a
    /// whole new log of their own (`driftguard replay`, whose output tests compare
    /// byte for byte), never for the live monitor ([`DecisionLog::create`]).
    ///
    /// # Errors
    /// [`DecisionLogError::Create`] naming the path.
    pub fn create_truncating(
        path: &std::path::Path,
        level: LogLevel,
    ) -> Result<Self, DecisionLogError> {
        let file = std::fs::File::create(path).map_err(|source| DecisionLogError::Create {
            path: path.display().to_string(),
            source,
        })?;
        Ok(Self::new(Box::new(io::BufWriter::new(file)), level))
    }

    /// The level.
    #[must_use]
    pub fn level(&self) -> LogLevel {
        self.level
    }

    /// Which decision lines this log keeps.
    #[must_use]
    pub fn wanted(&self) -> LineWanted {
        match (&self.out, self.level) {
            (None, _) => LineWanted::None,
            (Some(_), LogLevel::Event) => LineWanted::Events,
            (Some(_), LogLevel::Tick) => LineWanted::Every,
        }
    }

    /// Lines written.
    #[must_use]
    pub fn lines(&self) -> u64 {
        self.lines
    }

    /// A tick's decision line: written at [`LogLevel::Tick`], or when `is_event`.
    ///
    /// # Errors
    /// [`DecisionLogError::Write`].
    pub fn decision(&mut self, line: &str, is_event: bool) -> Result<(), DecisionLogError> {
        if is_event || self.level == LogLevel::Tick {
            self.write_line(line)?;
        }
        Ok(())
    }

    /// A daemon event (always written).
    ///
    /// # Errors
    /// [`DecisionLogError::Write`] / [`DecisionLogError::Serialize`].
    pub fn event(&mut self, event: &Event) -> Result<(), DecisionLogError> {
        let line = event.to_line()?;
        self.write_line(&line)
    }

    fn write_line(&mut self, line: &str) -> Result<(), DecisionLogError> {
        let Some(out) = self.out.as_mut() else {
            return Ok(());
        };
        // One record per line: a newline inside would split it.
        let line = line.trim_end_matches('\n');
        if line.contains('\n') {
            out.write_all(line.replace('\n', " ").as_bytes())?;
        } else {
            out.write_all(line.as_bytes())?;
        }
        out.write_all(b"\n")?;
        out.flush()?;
        self.lines += 1;
        Ok(())
    }
}

/// Whether the file at `path` is non-empty and does not end in a newline (a line
/// cut short by a crash).
fn ends_mid_line(path: &std::path::Path) -> io::Result<bool> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path)?;
    let len = f.metadata()?.len();
    if len == 0 {
        return Ok(false);
    }
    f.seek(SeekFrom::Start(len - 1))?;
    let mut last = [0u8; 1];
    f.read_exact(&mut last)?;
    Ok(last[0] != b'\n')
}

/// A writer into shared memory, for the unit tests of the log and of the daemon.
#[cfg(test)]
#[derive(Clone, Default)]
pub(crate) struct Shared(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

#[cfg(test)]
impl Write for Shared {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0
            .lock()
            .map_err(|_| io::Error::other("poisoned"))?
            .extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

#[cfg(test)]
impl Shared {
    /// What was written, as text.
    pub(crate) fn text(&self) -> String {
        self.0
            .lock()
            .map(|b| String::from_utf8_lossy(&b).into_owned())
            .unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn event_level_keeps_events_and_event_ticks_only() {
        let buf = Shared::default();
        let mut log = DecisionLog::new(Box::new(buf.clone()), LogLevel::Event);
        log.decision("{\"t\":1}", false).unwrap();
        log.decision("{\"t\":2}", true).unwrap();
        log.event(&Event::LinkLost {
            t_us: VehicleUs::from_us(5),
            silent_us: 3,
        })
        .unwrap();
        let text = String::from_utf8(buf.0.lock().unwrap().clone()).unwrap();
        assert_eq!(
            text,
            "{\"t\":2}\n{\"event\":\"link_lost\",\"t_us\":5,\"silent_us\":3}\n"
        );
        assert_eq!(log.lines(), 2);
    }

    #[test]
    fn create_appends_and_mends_a_cut_line_while_create_truncating_starts_afresh() {
        let dir = std::env::temp_dir().join(format!("dg-dlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("d.jsonl");
        std::fs::write(&p, "{\"a\":1}\n{\"cut\":").unwrap();
        let mut log = DecisionLog::create(&p, LogLevel::Event).unwrap();
        log.decision("{\"b\":2}", true).unwrap();
        drop(log);
        assert_eq!(
            std::fs::read_to_string(&p).unwrap(),
            "{\"a\":1}\n{\"cut\":\n{\"b\":2}\n"
        );
        let mut log = DecisionLog::create_truncating(&p, LogLevel::Event).unwrap();
        log.decision("{\"c\":3}", true).unwrap();
        drop(log);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "{\"c\":3}\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn tick_level_keeps_every_tick_and_lines_stay_single() {
        let buf = Shared::default();
        let mut log = DecisionLog::new(Box::new(buf.clone()), LogLevel::Tick);
        log.decision("{\"t\":1}", false).unwrap();
        log.decision("{\"a\":\n1}\n", false).unwrap();
        let text = String::from_utf8(buf.0.lock().unwrap().clone()).unwrap();
        assert_eq!(text, "{\"t\":1}\n{\"a\": 1}\n");
        let mut off = DecisionLog::disabled();
        off.decision("x", true).unwrap();
        assert_eq!(off.lines(), 0);
    }
}
