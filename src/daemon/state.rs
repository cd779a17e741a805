//! The monitor's persisted state (`state_file` / `--state-file`): what must survive a
//! crash and a restart with the same paths (systemd's `Restart=on-failure`).
//!
//! One small JSON file, rewritten whole and atomically each time (write a temporary
//! file next to it, fsync it, rename it over the old one, fsync the directory), so a
//! `kill -9` or a power cut leaves either the old or the new content, never a mix:
//!
//! ```json
//! {"version":1,
//!  "alarm":{"first_alarm_us":21000000,"response":"waiting","step":0,"policy":"ekf-source"},
//!  "signing":{"link_id":0,"clean_shutdown":false,"local_timestamp":376207043511,
//!             "streams":[{"link_id":0,"system_id":1,"component_id":1,"timestamp":376207043400}]}}
//! ```
//!
//! - `alarm` (absent: no alarm latched): written by the brain when the alarm latches
//!   and whenever the response state changes; `first_alarm_us` is the vehicle time of
//!   the latching fix, `response` / `step` the response machine's state
//!   (`idle`, `waiting`, `done`, `exhausted`; the step index into the policy) and
//!   `policy` the policy it belongs to. On start the monitor restores it
//!   ([`crate::monitor::Monitor::restore_latched`]); only an operator clears it
//!   (`driftguard monitor --clear-alarm --state-file FILE`, monitor stopped).
//! - `params` (absent: none): autopilot parameters the response changed (PX4's
//!   EKF2_GPS_CTRL = 0, `daemon::core`'s PX4 section) with the value before, written
//!   before the PARAM_SET goes; `restore_due` once the alarm is cleared (the operator's
//!   command, or `--clear-alarm`, which cannot reach the vehicle and leaves the restore
//!   to the monitor's next connection); removed when the autopilot confirms the
//!   restore. An older build refuses a file with this field (fail closed).
//! - `signing` (absent: no signing key): the link's MAVLink 2 signing timestamps
//!   ([`crate::link::transport::SigningTimestamps`]), written every
//!   [`SIGNING_SAVE_INTERVAL`] while they change and at shutdown.
//!
//! A missing file is an empty state (first start); a file that cannot be parsed
//! refuses to start (one line naming it): silently starting unlatched is the defect
//! this file exists to prevent.

use crate::time::VehicleUs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::link::transport::SigningTimestamps;
use crate::monitor::ResponseState;

/// How often the signing timestamps are saved while they change (the MAVLink
/// signing guide asks for at least once a minute); also the margin added on a
/// restore after a crash.
pub const SIGNING_SAVE_INTERVAL: Duration = Duration::from_secs(5);

/// The file's format version.
pub const STATE_VERSION: u32 = 1;

/// Errors of the state file (each one line naming the file).
#[derive(Debug, Error)]
pub enum StateError {
    /// Reading, writing, syncing or renaming failed.
    #[error("state file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        #[source]
        source: io::Error,
    },
    /// The content is not a state file of this version.
    #[error(
        "state file {path}: cannot be read ({detail}); refusing to start without the latched alarm it may hold (move it away to start afresh)"
    )]
    Parse {
        /// The file.
        path: String,
        /// What is wrong.
        detail: String,
    },
}

/// A latched alarm as persisted.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PersistedAlarm {
    /// Vehicle time of the latching fix (serialised as its µs).
    pub first_alarm_us: VehicleUs,
    /// The response machine's state name (`idle`, `waiting`, `done`, `exhausted`).
    pub response: String,
    /// The step index (for `waiting` and `done`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<usize>,
    /// The response policy the state belongs to (`ekf-source,mode:rtl`).
    pub policy: String,
}

impl PersistedAlarm {
    /// The alarm at `first_alarm_us` with `response` under `policy`.
    #[must_use]
    pub fn new(first_alarm_us: VehicleUs, response: ResponseState, policy: &str) -> Self {
        let step = match response {
            ResponseState::Waiting { index } | ResponseState::Done { index } => Some(index),
            ResponseState::Idle | ResponseState::Exhausted => None,
        };
        Self {
            first_alarm_us,
            response: response.name().to_owned(),
            step,
            policy: policy.to_owned(),
        }
    }

    /// The response state, if the name and step make one.
    #[must_use]
    pub fn response_state(&self) -> Option<ResponseState> {
        match (self.response.as_str(), self.step) {
            ("idle", _) => Some(ResponseState::Idle),
            ("waiting", Some(index)) => Some(ResponseState::Waiting { index }),
            ("done", Some(index)) => Some(ResponseState::Done { index }),
            ("exhausted", _) => Some(ResponseState::Exhausted),
            _ => None,
        }
    }

    /// One line for people (what `--clear-alarm` prints).
    #[must_use]
    pub fn describe(&self) -> String {
        let step = self.step.map(|s| format!(" step {s}")).unwrap_or_default();
        format!(
            "alarm latched at vehicle time {} us, response {}{step} of policy {}",
            self.first_alarm_us, self.response, self.policy
        )
    }
}

/// An autopilot parameter the response changed (PX4's EKF2_GPS_CTRL = 0): its value
/// before, kept until the change is undone and confirmed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PersistedParam {
    /// The parameter (`EKF2_GPS_CTRL`).
    pub name: String,
    /// Its value before the change (what the restore sets).
    pub original: i64,
    /// The value the response set.
    pub set_to: i64,
    /// MAV_PARAM_TYPE of the parameter (6 = INT32).
    pub param_type: u8,
    /// The alarm was cleared: the restore is due (and not yet confirmed).
    pub restore_due: bool,
}

impl PersistedParam {
    /// One line for people (what `--clear-alarm` prints).
    #[must_use]
    pub fn describe(&self) -> String {
        format!(
            "{} was set to {} by the response (it was {})",
            self.name, self.set_to, self.original
        )
    }
}

/// The whole persisted state.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PersistedState {
    /// [`STATE_VERSION`].
    pub version: u32,
    /// The latched alarm, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alarm: Option<PersistedAlarm>,
    /// Autopilot parameters the response changed and that are not restored yet
    /// (absent: none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub params: Vec<PersistedParam>,
    /// The link's signing timestamps, if signing is on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signing: Option<SigningTimestamps>,
}

impl Default for PersistedState {
    fn default() -> Self {
        Self {
            version: STATE_VERSION,
            alarm: None,
            params: Vec::new(),
            signing: None,
        }
    }
}

fn io_err(path: &Path) -> impl Fn(io::Error) -> StateError + '_ {
    move |source| StateError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Read the state at `path`: the default (empty) state when the file does not exist.
///
/// # Errors
/// [`StateError::Io`] when it exists but cannot be read, [`StateError::Parse`] when
/// it is not a state file of this version.
pub fn load(path: &Path) -> Result<PersistedState, StateError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(PersistedState::default()),
        Err(e) => return Err(io_err(path)(e)),
    };
    let parse = |detail: String| StateError::Parse {
        path: path.display().to_string(),
        detail,
    };
    let state: PersistedState = serde_json::from_str(&text).map_err(|e| parse(e.to_string()))?;
    if state.version != STATE_VERSION {
        return Err(parse(format!(
            "version {}, this build reads {STATE_VERSION}",
            state.version
        )));
    }
    if let Some(a) = &state.alarm
        && a.response_state().is_none()
    {
        return Err(parse(format!(
            "alarm.response {:?} with step {:?} is not a response state",
            a.response, a.step
        )));
    }
    Ok(state)
}

/// Write `state` to `path` atomically and durably: a temporary file in the same
/// directory, fsynced, renamed over `path`, then the directory fsynced.
///
/// # Errors
/// [`StateError::Io`] naming the file.
pub fn save(path: &Path, state: &PersistedState) -> Result<(), StateError> {
    let err = io_err(path);
    let mut text = serde_json::to_string(state).map_err(|e| err(io::Error::other(e)))?;
    text.push('\n');
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "state".to_owned());
    let tmp = dir.join(format!(".{name}.tmp"));
    {
        let mut f = std::fs::File::create(&tmp).map_err(&err)?;
        f.write_all(text.as_bytes()).map_err(&err)?;
        f.sync_all().map_err(&err)?;
    }
    std::fs::rename(&tmp, path).map_err(&err)?;
    // The rename is durable once the directory is synced (not possible everywhere:
    // opening a directory fails on some systems; the rename itself is still atomic).
    if let Ok(d) = std::fs::File::open(&dir) {
        d.sync_all().map_err(&err)?;
    }
    Ok(())
}

/// The state file shared by the brain (alarm) and the link's signing saver: each
/// updates its part and the whole file is rewritten under one lock.
#[derive(Debug)]
pub struct StateStore {
    path: PathBuf,
    state: Mutex<PersistedState>,
}

impl StateStore {
    /// Open (read) the state at `path`; absent = empty.
    ///
    /// # Errors
    /// As [`load`].
    pub fn open(path: &Path) -> Result<Self, StateError> {
        Ok(Self {
            state: Mutex::new(load(path)?),
            path: path.to_path_buf(),
        })
    }

    /// The file.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The state as loaded or last written.
    #[must_use]
    pub fn snapshot(&self) -> PersistedState {
        match self.state.lock() {
            Ok(s) => s.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    fn update(&self, f: impl FnOnce(&mut PersistedState)) -> Result<(), StateError> {
        let mut guard = match self.state.lock() {
            Ok(s) => s,
            Err(p) => p.into_inner(),
        };
        let mut next = guard.clone();
        f(&mut next);
        if next == *guard {
            return Ok(());
        }
        save(&self.path, &next)?;
        *guard = next;
        Ok(())
    }

    /// Persist the alarm (or its absence); a no-op when unchanged.
    ///
    /// # Errors
    /// As [`save`].
    pub fn set_alarm(&self, alarm: Option<PersistedAlarm>) -> Result<(), StateError> {
        self.update(|s| s.alarm = alarm)
    }

    /// Persist the record of parameter `name` (`None`: restored, forgotten); a no-op
    /// when unchanged.
    ///
    /// # Errors
    /// As [`save`].
    pub fn set_param(&self, name: &str, param: Option<PersistedParam>) -> Result<(), StateError> {
        self.update(|s| {
            let at = s.params.iter().position(|p| p.name == name);
            match (at, param) {
                (Some(i), Some(p)) => s.params[i] = p,
                (None, Some(p)) => s.params.push(p),
                (Some(i), None) => {
                    s.params.remove(i);
                }
                (None, None) => {}
            }
        })
    }

    /// Mark every changed parameter's restore due (the alarm is cleared); returns
    /// the records.
    ///
    /// # Errors
    /// As [`save`].
    pub fn restore_params_due(&self) -> Result<Vec<PersistedParam>, StateError> {
        self.update(|s| s.params.iter_mut().for_each(|p| p.restore_due = true))?;
        Ok(self.snapshot().params)
    }

    /// Persist the signing timestamps; a no-op when unchanged.
    ///
    /// # Errors
    /// As [`save`].
    pub fn set_signing(&self, signing: Option<SigningTimestamps>) -> Result<(), StateError> {
        self.update(|s| s.signing = signing)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_a_missing_file_is_empty_and_junk_refuses() {
        let dir = std::env::temp_dir().join(format!("dg-state-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| unreachable!("{e}"));
        let p = dir.join("state.json");
        let _ = std::fs::remove_file(&p);
        assert_eq!(load(&p).ok(), Some(PersistedState::default()));
        let store = StateStore::open(&p).unwrap_or_else(|e| unreachable!("{e}"));
        let alarm = PersistedAlarm::new(
            VehicleUs::from_us(7),
            ResponseState::Waiting { index: 1 },
            "ekf-source,mode:rtl",
        );
        assert_eq!(
            alarm.response_state(),
            Some(ResponseState::Waiting { index: 1 })
        );
        store
            .set_alarm(Some(alarm.clone()))
            .unwrap_or_else(|e| unreachable!("{e}"));
        let back = load(&p).unwrap_or_else(|e| unreachable!("{e}"));
        assert_eq!(back.alarm, Some(alarm));
        std::fs::write(&p, "{\"version\":1,\"alarm\":").unwrap_or_else(|e| unreachable!("{e}"));
        assert!(matches!(load(&p), Err(StateError::Parse { .. })));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_changed_parameter_survives_and_clear_marks_its_restore_due() {
        let dir = std::env::temp_dir().join(format!("dg-state-param-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| unreachable!("{e}"));
        let p = dir.join("state.json");
        let _ = std::fs::remove_file(&p);
        let store = StateStore::open(&p).unwrap_or_else(|e| unreachable!("{e}"));
        let held = PersistedParam {
            name: "EKF2_GPS_CTRL".to_owned(),
            original: 7,
            set_to: 0,
            param_type: 6,
            restore_due: false,
        };
        store
            .set_param("EKF2_GPS_CTRL", Some(held.clone()))
            .unwrap_or_else(|e| unreachable!("{e}"));
        store
            .set_alarm(Some(PersistedAlarm::new(
                crate::time::VehicleUs::from_us(7),
                ResponseState::Done { index: 0 },
                "ekf-source",
            )))
            .unwrap_or_else(|e| unreachable!("{e}"));
        // A restart reads both; `--clear-alarm` drops the alarm and marks the restore.
        let again = StateStore::open(&p).unwrap_or_else(|e| unreachable!("{e}"));
        assert_eq!(again.snapshot().params, std::slice::from_ref(&held));
        again
            .set_alarm(None)
            .unwrap_or_else(|e| unreachable!("{e}"));
        let due = again
            .restore_params_due()
            .unwrap_or_else(|e| unreachable!("{e}"));
        assert!(due[0].restore_due);
        let back = load(&p).unwrap_or_else(|e| unreachable!("{e}"));
        assert!(back.alarm.is_none());
        assert!(back.params[0].restore_due);
        // Confirmed: forgotten, and the field leaves the file.
        again
            .set_param("EKF2_GPS_CTRL", None)
            .unwrap_or_else(|e| unreachable!("{e}"));
        let text = std::fs::read_to_string(&p).unwrap_or_else(|e| unreachable!("{e}"));
        assert!(!text.contains("params"), "{text}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
