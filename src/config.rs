//! The monitor's configuration: a TOML file (`driftguard monitor --config FILE`) and the
//! command-line flags that override it, checked into one validated [`MonitorConfig`].
//!
//! Contract (config fails closed):
//! - every table is `deny_unknown_fields`: a misspelt key refuses to start;
//! - absent means the documented default (the `DEFAULT_*` constants and
//!   [`MonitorConfig::default`]); present but invalid means a one-line
//!   [`ConfigError`] that names the key (`streams.gps_raw_int_hz: must be in (0, 50], found 0`);
//! - flags ([`Overrides`]) replace the file's value of the same key before validation, so a
//!   bad flag is reported under its key too;
//! - validated values carry units in their names (`heartbeat_timeout_us`, `interval_us`).
//!
//! The file, every key optional:
//!
//! ```toml
//! connect = "udpin:0.0.0.0:14550"   # udpin:/udpout:/tcpin:/tcpout:/serial:DEVICE:BAUD (MAVProxy's udp:, tcp:, DEVICE,BAUD too)
//! mode = "watch"                    # fly | watch
//! response = "extnav,ekf-source,mode:land"  # alarm | extnav | ekf-source | mode:NAME, comma = escalation
//! model_dir = "/opt/driftguard/model"  # absent: the shipped model
//! record = "/var/log/driftguard/flight.tlog"
//! signing_key = "/etc/driftguard/signing.key"
//! state_file = "/var/lib/driftguard/state.json"  # latched alarm + signing timestamps; absent: `monitor` keeps them at default_state_file()
//! target_system = 1                 # the vehicle's system id (default 1)
//! profile = "real"                 # the ins check's vehicle profile: real (the shipped one, default) | sitl (the model's table) | FILE (driftguard calibrate --logs)
//!
//! [decision_log]
//! path = "/var/log/driftguard/decisions.jsonl"
//! level = "event"                   # event | tick
//!
//! [mission]
//! goal_enu_m = [0.0, 180.0, 20.0]   # ENU metres about home; absent: the default scenario's
//! obstacle_radius_m = 10.0          # protection radius around an ADS-B track
//!
//! [link]
//! heartbeat_timeout_s = 3.0
//! recv_timeout_ms = 200
//!
//! [streams]                         # Hz; 0 = do not request
//! gps_raw_int_hz = 5.0
//! global_position_int_hz = 5.0
//! adsb_vehicle_hz = 5.0
//! sim_state_hz = 5.0
//! ekf_status_report_hz = 1.0
//! imu_hz = 50.0                     # HIGHRES_IMU; if refused SCALED_IMU, then RAW_IMU (optional)
//! attitude_hz = 50.0                # ATTITUDE (optional)
//! scaled_pressure_hz = 50.0         # SCALED_PRESSURE (optional)
//!
//! [commands]
//! ack_timeout_s = 1.0
//! max_attempts = 8
//!
//! [detector]
//! primary = "bocpd_dq"              # whose first alarm latches (default: the shipped primary)
//!                                   # bocpd_dq|ins (the default) | bocpd_dq | bocpd | page_hinkley | threshold | lstm_ae
//! # the paper's BOCPD on q ("bocpd"); absent: the paper's configuration
//! hazard = 0.01                     # constant hazard H
//! tau = 10                          # alarm when the MAP run length <= tau
//! warmup = 50                       # ticks before an alarm is possible
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;
use thiserror::Error;

pub use crate::daemon::StreamIntervals;
pub use crate::monitor::decision_log::LogLevel;
pub use crate::monitor::{DetectorOverrides, Mode, Policy};

/// Default connection: listen for the autopilot on UDP 14550 (MAVProxy's
/// `--out udp:COMPANION:14550`, ArduPilot's companion port convention).
pub const DEFAULT_CONNECT: &str = "udpin:0.0.0.0:14550";
/// Default response policy: `extnav` first — the companion's filter
/// rolls back to the change point and its unaided estimate is streamed to the
/// autopilot's ExternalNav source set — skipped to the paper's fallback
/// (`ekf-source`: the autopilot's own non-GNSS source set) when the filter is not
/// available at the alarm, and `mode:land` when both fail or when the companion's
/// uncertainty passes its bound. `docs/fallback.md`.
pub const DEFAULT_RESPONSE: &str = "extnav,ekf-source,mode:land";
/// Default heartbeat timeout (s): three missed 1 Hz heartbeats, as a GCS declares link loss.
pub const DEFAULT_HEARTBEAT_TIMEOUT_S: f64 = 3.0;
/// Default bound on one receive (ms).
pub const DEFAULT_RECV_TIMEOUT_MS: u64 = 200;
/// The vehicle served when `target_system` is absent: ArduPilot's and PX4's default
/// system id.
pub const DEFAULT_TARGET_SYSTEM: u8 = 1;
/// Default GNSS stream rate (Hz): the tick rate, dt = 0.2 s (the default scene, `fixtures/scenarios/paper.toml`).
pub const DEFAULT_GPS_HZ: f64 = 5.0;
/// Default EKF_STATUS_REPORT rate (Hz).
pub const DEFAULT_EKF_STATUS_HZ: f64 = 1.0;
/// Default protection radius around an ADS-B track (m): ADSB_VEHICLE carries no size;
/// the default scenario's obstacle radius (`fixtures/scenarios/paper.toml`).
pub const DEFAULT_OBSTACLE_RADIUS_M: f64 = 10.0;
/// Default per-attempt ack timeout (s), MAVLink command protocol guidance.
pub const DEFAULT_ACK_TIMEOUT_S: f64 = 1.0;
/// Default transmissions per command (the first included): 8, not a GCS's usual 3,
/// because the command that matters is a failsafe on a link that may be losing: at 30 %
/// loss each way one round trip succeeds with p = 0.49, so 3 attempts fail 13 % of the
/// time and 8 fail 0.5 % (8 s of trying at 1 s each; measured by tests/link_quality.rs).
pub const DEFAULT_MAX_ATTEMPTS: u8 = 8;
/// Default IMU, ATTITUDE and SCALED_PRESSURE rate (Hz): 50 Hz, 20 ms (the
/// bundled SITL's sensor rate). These streams are optional: refused or silent, the
/// monitor ticks on without the `ins` check.
pub const DEFAULT_INERTIAL_HZ: f64 = 50.0;
/// Highest stream rate accepted (Hz).
pub const MAX_STREAM_HZ: f64 = 50.0;

/// A configuration that cannot be used. Display is one line naming the key.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("config {path}: cannot read: {reason}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        reason: String,
    },
    /// The file is not valid TOML for this schema (unknown key, wrong type).
    #[error("config {path}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// The parser's message (names the key and line).
        message: String,
    },
    /// A value is out of its range.
    #[error("{key}: {reason}")]
    Invalid {
        /// The key (`streams.gps_raw_int_hz`).
        key: &'static str,
        /// What is wrong, with the value found.
        reason: String,
    },
}

fn invalid(key: &'static str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key,
        reason: reason.into(),
    }
}

fn parse_mode(s: &str) -> Result<Mode, ConfigError> {
    match s {
        "fly" => Ok(Mode::Fly),
        "watch" => Ok(Mode::Watch),
        _ => Err(invalid(
            "mode",
            format!("must be fly or watch, found {s:?}"),
        )),
    }
}

/// Parse `decision_log.level`: `event` / `tick` (`debug` is accepted for `tick`).
///
/// # Errors
/// [`ConfigError::Invalid`] naming `decision_log.level`.
pub fn parse_log_level(s: &str) -> Result<LogLevel, ConfigError> {
    match s {
        "event" => Ok(LogLevel::Event),
        "tick" | "debug" => Ok(LogLevel::Tick),
        _ => Err(invalid(
            "decision_log.level",
            format!("must be event or tick, found {s:?}"),
        )),
    }
}

/// Parse a response policy (`alarm`, `ekf-source`, `mode:NAME`, comma = escalation)
/// with the response machine's own parser.
///
/// # Errors
/// [`ConfigError::Invalid`] naming `response`.
pub fn parse_response(s: &str) -> Result<Policy, ConfigError> {
    Policy::parse(s).map_err(|e| invalid("response", e.to_string()))
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    connect: Option<String>,
    mode: Option<String>,
    response: Option<String>,
    model_dir: Option<PathBuf>,
    record: Option<PathBuf>,
    signing_key: Option<PathBuf>,
    state_file: Option<PathBuf>,
    target_system: Option<i64>,
    profile: Option<String>,
    #[serde(default)]
    decision_log: RawDecisionLog,
    #[serde(default)]
    mission: RawMission,
    #[serde(default)]
    link: RawLink,
    #[serde(default)]
    streams: RawStreams,
    #[serde(default)]
    commands: RawCommands,
    #[serde(default)]
    detector: RawDetector,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDecisionLog {
    path: Option<PathBuf>,
    level: Option<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMission {
    goal_enu_m: Option<[f64; 3]>,
    obstacle_radius_m: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLink {
    heartbeat_timeout_s: Option<f64>,
    recv_timeout_ms: Option<i64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStreams {
    gps_raw_int_hz: Option<f64>,
    global_position_int_hz: Option<f64>,
    adsb_vehicle_hz: Option<f64>,
    sim_state_hz: Option<f64>,
    ekf_status_report_hz: Option<f64>,
    imu_hz: Option<f64>,
    attitude_hz: Option<f64>,
    scaled_pressure_hz: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCommands {
    ack_timeout_s: Option<f64>,
    max_attempts: Option<i64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDetector {
    primary: Option<String>,
    hazard: Option<f64>,
    tau: Option<i64>,
    warmup: Option<i64>,
}

/// Command-line values that replace the file's (every `None` keeps the file's value).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    /// `--connect`.
    pub connect: Option<String>,
    /// `--mode`.
    pub mode: Option<String>,
    /// `--response`.
    pub response: Option<String>,
    /// `--model`.
    pub model_dir: Option<PathBuf>,
    /// `--decision-log`.
    pub decision_log: Option<PathBuf>,
    /// `--log-level` of the decision log.
    pub decision_log_level: Option<String>,
    /// `--record`.
    pub record: Option<PathBuf>,
    /// `--signing-key`.
    pub signing_key: Option<PathBuf>,
    /// `--state-file`.
    pub state_file: Option<PathBuf>,
    /// `--target-system`.
    pub target_system: Option<u8>,
    /// `--heartbeat-timeout`.
    pub heartbeat_timeout_s: Option<f64>,
    /// `--profile`.
    pub profile: Option<String>,
}

/// The values of `detector.primary`, the default first: the latched any-of of
/// `bocpd_dq` and `ins` ([`crate::monitor::detectors::DEFAULT_PRIMARY`]), then the
/// detectors that can latch alone (`ins` is offered only inside the any-of).
pub const PRIMARY_CHOICES: [&str; 6] = [
    crate::monitor::detectors::DEFAULT_PRIMARY,
    "bocpd_dq",
    "bocpd",
    "page_hinkley",
    "threshold",
    "lstm_ae",
];

/// Where `driftguard monitor` keeps its state (the latched alarm, the response state,
/// the signing timestamps) when neither `--state-file` nor the config's `state_file`
/// names a file: `$XDG_STATE_HOME/driftguard/state.json`, else
/// `$HOME/.local/state/driftguard/state.json` (the XDG base-directory default for
/// state). `None` when neither variable is set to an absolute path (a service without
/// a home: give it `state_file`).
///
/// Why a default at all: a latched alarm is the one thing a restart must not forget
/// (a monitor restarted mid-attack would otherwise report the spoofed fix as nominal),
/// so the safe behaviour needs no flag; `--no-state-file` opts out. Why this path:
/// it is per user, survives reboots, and is the place the XDG specification gives to
/// "state data that should persist between (application) restarts"; a systemd service
/// sets `StateDirectory=` and `state_file` instead.
#[must_use]
pub fn default_state_file() -> Option<PathBuf> {
    default_state_file_from(
        std::env::var_os("XDG_STATE_HOME").as_deref(),
        std::env::var_os("HOME").as_deref(),
    )
}

/// [`default_state_file`] for the given `XDG_STATE_HOME` and `HOME` (relative paths
/// are ignored, as the XDG specification says).
#[must_use]
pub fn default_state_file_from(
    xdg_state_home: Option<&std::ffi::OsStr>,
    home: Option<&std::ffi::OsStr>,
) -> Option<PathBuf> {
    let absolute = |v: Option<&std::ffi::OsStr>| v.map(PathBuf::from).filter(|p| p.is_absolute());
    absolute(xdg_state_home)
        .or_else(|| absolute(home).map(|h| h.join(".local").join("state")))
        .map(|base| base.join("driftguard").join("state.json"))
}

/// The validated configuration of `driftguard monitor`.
#[derive(Debug, Clone, PartialEq)]
pub struct MonitorConfig {
    /// Connection string.
    pub connect: String,
    /// Fly or watch.
    pub mode: Mode,
    /// The policy text as given (for logs).
    pub response_text: String,
    /// The response policy, escalation order.
    pub response: Policy,
    /// Model directory; `None` = the shipped model.
    pub model_dir: Option<PathBuf>,
    /// Decision log file; `None` = no decision log.
    pub decision_log: Option<PathBuf>,
    /// Decision log level.
    pub decision_log_level: LogLevel,
    /// Tlog recording of everything received and sent.
    pub record: Option<PathBuf>,
    /// Signing key file.
    pub signing_key: Option<PathBuf>,
    /// Persisted state (latched alarm, response state, signing timestamps), kept
    /// across restarts; `None` = not kept.
    pub state_file: Option<PathBuf>,
    /// The vehicle's system id; `None` = the first autopilot heard.
    pub target_system: Option<u8>,
    /// Goal, ENU metres about home; `None` = the default scenario's goal.
    pub goal_enu_m: Option<[f64; 3]>,
    /// Protection radius around an ADS-B track (m).
    pub obstacle_radius_m: f64,
    /// No autopilot HEARTBEAT for this long = link lost (µs).
    pub heartbeat_timeout_us: u64,
    /// Bound on one receive (ms).
    pub recv_timeout_ms: u64,
    /// Stream requests.
    pub streams: StreamIntervals,
    /// Per-attempt ack timeout (µs).
    pub ack_timeout_us: u64,
    /// Transmissions per command.
    pub max_attempts: u8,
    /// Detector overrides.
    pub detector: DetectorOverrides,
    /// The `ins` check's vehicle profile ([`crate::monitor::profile`]): the key's
    /// choice, `real` when absent (a real vehicle's noise; the simulator's sensors are
    /// an order of magnitude cleaner, docs/profiles.md); `None` = `sitl`, the model's
    /// own table.
    pub profile: Option<crate::monitor::VehicleProfile>,
    /// The `profile` key or flag as given; `None` when absent (the command's default:
    /// `monitor` and `replay` take `real`, `rehearse` the simulator's `sitl`).
    pub profile_text: Option<String>,
}

impl Default for MonitorConfig {
    fn default() -> Self {
        // The defaults are exactly what an empty file validates to.
        validate(RawConfig::default()).unwrap_or_else(|_| unreachable_defaults())
    }
}

/// The documented defaults written out (used only if validating the empty file failed,
/// which a unit test rules out).
fn unreachable_defaults() -> MonitorConfig {
    MonitorConfig {
        connect: DEFAULT_CONNECT.to_owned(),
        mode: Mode::Watch,
        response_text: DEFAULT_RESPONSE.to_owned(),
        response: Policy::parse(DEFAULT_RESPONSE).unwrap_or_else(|_| Policy::alarm_only()),
        model_dir: None,
        decision_log: None,
        decision_log_level: LogLevel::Event,
        record: None,
        signing_key: None,
        state_file: None,
        target_system: Some(DEFAULT_TARGET_SYSTEM),
        goal_enu_m: None,
        obstacle_radius_m: DEFAULT_OBSTACLE_RADIUS_M,
        heartbeat_timeout_us: 3_000_000,
        recv_timeout_ms: DEFAULT_RECV_TIMEOUT_MS,
        streams: StreamIntervals {
            gps_raw_int_us: Some(200_000),
            global_position_int_us: Some(200_000),
            adsb_vehicle_us: Some(200_000),
            sim_state_us: Some(200_000),
            ekf_status_report_us: Some(1_000_000),
            imu_us: Some(20_000),
            attitude_us: Some(20_000),
            scaled_pressure_us: Some(20_000),
        },
        ack_timeout_us: 1_000_000,
        max_attempts: DEFAULT_MAX_ATTEMPTS,
        detector: DetectorOverrides::default(),
        profile: crate::monitor::VehicleProfile::shipped_real().ok(),
        profile_text: None,
    }
}

impl MonitorConfig {
    /// Parse TOML text (`source` names it in errors) and apply `overrides`.
    ///
    /// # Errors
    /// [`ConfigError::Parse`] for TOML/schema errors, [`ConfigError::Invalid`] for
    /// out-of-range values.
    pub fn from_toml(text: &str, source: &str, overrides: &Overrides) -> Result<Self, ConfigError> {
        let raw: RawConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: source.to_owned(),
            message: parse_message(text, &e),
        })?;
        validate(apply(raw, overrides))
    }

    /// Load `path` (if any) and apply `overrides`; no file = the defaults + overrides.
    ///
    /// # Errors
    /// [`ConfigError::Io`] when the file cannot be read, else as [`Self::from_toml`].
    pub fn load(path: Option<&Path>, overrides: &Overrides) -> Result<Self, ConfigError> {
        match path {
            None => validate(apply(RawConfig::default(), overrides)),
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| ConfigError::Io {
                    path: p.display().to_string(),
                    reason: e.to_string(),
                })?;
                Self::from_toml(&text, &p.display().to_string(), overrides)
            }
        }
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// A TOML error as one readable line: `line L, column C (the line's text): what`.
/// The parser's own rendering is a multi-line snippet with a caret; squashed onto one
/// line it reads `| 4 | key = "x" | ^^^^^^`, so the position and the line are said in
/// words instead, and the parser's message (which names the key or the field) follows.
fn parse_message(text: &str, e: &toml::de::Error) -> String {
    let what = one_line(e.message());
    let Some(start) = e.span().map(|s| s.start.min(text.len())) else {
        return what;
    };
    let before = text.get(..start).unwrap_or("");
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = text
        .get(line_start..start)
        .map_or(1, |t| t.chars().count() + 1);
    let line_text = text
        .get(line_start..)
        .and_then(|t| t.lines().next())
        .unwrap_or("")
        .trim();
    if line_text.is_empty() {
        format!("line {line}, column {column}: {what}")
    } else {
        format!("line {line}, column {column} ({line_text}): {what}")
    }
}

fn apply(mut raw: RawConfig, o: &Overrides) -> RawConfig {
    fn set<T: Clone>(slot: &mut Option<T>, v: &Option<T>) {
        if let Some(v) = v {
            *slot = Some(v.clone());
        }
    }
    set(&mut raw.connect, &o.connect);
    set(&mut raw.mode, &o.mode);
    set(&mut raw.response, &o.response);
    set(&mut raw.model_dir, &o.model_dir);
    set(&mut raw.decision_log.path, &o.decision_log);
    set(&mut raw.decision_log.level, &o.decision_log_level);
    set(&mut raw.record, &o.record);
    set(&mut raw.signing_key, &o.signing_key);
    set(&mut raw.state_file, &o.state_file);
    if let Some(id) = o.target_system {
        raw.target_system = Some(i64::from(id));
    }
    set(&mut raw.link.heartbeat_timeout_s, &o.heartbeat_timeout_s);
    set(&mut raw.profile, &o.profile);
    raw
}

fn seconds_to_us(key: &'static str, s: f64, min_s: f64, max_s: f64) -> Result<u64, ConfigError> {
    if !(min_s..=max_s).contains(&s) {
        return Err(invalid(
            key,
            format!("must be in [{min_s}, {max_s}] s, found {s}"),
        ));
    }
    // In range, so the product is finite, non-negative and below 2^53.
    Ok((s * 1e6).round() as u64)
}

fn interval(
    key: &'static str,
    hz: Option<f64>,
    default_hz: f64,
) -> Result<Option<i32>, ConfigError> {
    let hz = hz.unwrap_or(default_hz);
    if !(0.0..=MAX_STREAM_HZ).contains(&hz) {
        return Err(invalid(
            key,
            format!("must be in [0, {MAX_STREAM_HZ}] Hz (0 = not requested), found {hz}"),
        ));
    }
    if hz == 0.0 {
        return Ok(None);
    }
    // hz ≥ 1/2147 s would overflow i32 µs: refuse rates below 0.001 Hz.
    if hz < 1e-3 {
        return Err(invalid(key, format!("must be 0 or ≥ 0.001 Hz, found {hz}")));
    }
    Ok(Some((1e6 / hz).round() as i32))
}

/// Check a connection string and put it in the one form the link knows
/// (`udpin:HOST:PORT`, `udpout:HOST:PORT`, `tcpin:HOST:PORT`, `tcpout:HOST:PORT`,
/// `serial:DEVICE:BAUD`). The strings people copy from MAVProxy / pymavlink are
/// translated with pymavlink's meaning: `udp:HOST:PORT` listens (= `udpin:`), `tcp:HOST:PORT`
/// connects (= `tcpout:`), `DEVICE,BAUD` is a serial port (= `serial:DEVICE:BAUD`).
/// Strings whose meaning differs between tools (a bare `HOST:PORT`: pymavlink listens,
/// mavlink-router's `-e` sends) or that the link cannot do (`udpbcast:`) are refused
/// with the equivalent to write instead.
///
/// # Errors
/// One line naming the problem (no scheme, no or bad port, bad baud rate, …).
pub fn normalise_connect(s: &str) -> Result<String, String> {
    let s = s.trim();
    let (scheme, rest) = match s.split_once(':') {
        Some((scheme, rest)) if !scheme.contains('/') && !scheme.contains('[') => (scheme, rest),
        _ => {
            // MAVProxy's serial form: `/dev/ttyACM0,115200`.
            if let Some((device, baud)) = s.split_once(',') {
                let baud = parse_baud(baud, s)?;
                return Ok(format!("serial:{device}:{baud}"));
            }
            if s.starts_with('/') {
                return Err(format!(
                    "{s:?} has no baud rate: write serial:{s}:BAUD (e.g. serial:{s}:921600)"
                ));
            }
            return Err(format!(
                "{s:?} has no scheme: want udpin:HOST:PORT (listen), udpout:HOST:PORT (send to), tcpin:HOST:PORT (accept), tcpout:HOST:PORT (connect to) or serial:DEVICE:BAUD"
            ));
        }
    };
    match scheme {
        "udpin" | "tcpin" => {
            let (host, port) = host_port(rest, s, true)?;
            Ok(format!("{scheme}:{host}:{port}"))
        }
        "udpout" | "tcpout" => {
            let (host, port) = host_port(rest, s, false)?;
            Ok(format!("{scheme}:{host}:{port}"))
        }
        // pymavlink / MAVProxy `--master`: `udp:` binds and listens, `tcp:` connects.
        "udp" => {
            let (host, port) = host_port(rest, s, true)?;
            Ok(format!("udpin:{host}:{port}"))
        }
        "tcp" => {
            let (host, port) = host_port(rest, s, false)?;
            Ok(format!("tcpout:{host}:{port}"))
        }
        "udpbcast" | "udpcast" => {
            let (host, port) = host_port(rest, s, false)?;
            Err(format!(
                "{s:?}: broadcast is not supported; send to the autopilot with udpout:HOST:{port}, or listen with udpin:0.0.0.0:{port} (host {host} not used)"
            ))
        }
        "serial" => {
            let (device, baud) = rest.rsplit_once(':').ok_or_else(|| {
                format!(
                    "{s:?} has no baud rate: write serial:{rest}:BAUD (e.g. serial:{rest}:921600)"
                )
            })?;
            if device.is_empty() {
                return Err(format!("{s:?} has no device: write serial:DEVICE:BAUD"));
            }
            let baud = parse_baud(baud, s)?;
            Ok(format!("serial:{device}:{baud}"))
        }
        _ if scheme.parse::<u16>().is_ok() || rest.parse::<u16>().is_ok() => Err(format!(
            "{s:?} has no scheme (pymavlink listens on a bare HOST:PORT, mavlink-router's -e sends to one): write udpin:{s} to listen or udpout:{s} to send"
        )),
        _ => Err(format!(
            "unknown scheme {scheme:?} in {s:?}: want udpin:, udpout:, tcpin:, tcpout: or serial:DEVICE:BAUD (MAVProxy's udp: and tcp: are read as udpin: and tcpout:)"
        )),
    }
}

/// Split `HOST:PORT` (the host may be a bracketed IPv6 address) and check the port
/// (0, "any free port", only where we listen).
fn host_port<'a>(rest: &'a str, whole: &str, listen: bool) -> Result<(&'a str, u16), String> {
    let Some((host, port)) = rest.rsplit_once(':') else {
        return Err(format!(
            "{whole:?} has no port: want HOST:PORT, e.g. 0.0.0.0:14550"
        ));
    };
    if host.is_empty() || host.chars().any(char::is_whitespace) {
        return Err(format!(
            "{whole:?} has no host: want HOST:PORT, e.g. 0.0.0.0:14550"
        ));
    }
    match port.parse::<u32>() {
        Ok(p) if p <= 65_535 && (listen || p > 0) => Ok((host, p as u16)),
        Ok(p) => Err(format!(
            "{whole:?}: port {p} is out of range {}..=65535",
            u8::from(!listen)
        )),
        Err(_) => Err(format!("{whole:?}: port {port:?} is not a number")),
    }
}

/// Check a serial baud rate.
fn parse_baud(baud: &str, whole: &str) -> Result<u32, String> {
    match baud.trim().parse::<u32>() {
        Ok(b) if b > 0 => Ok(b),
        _ => Err(format!(
            "{whole:?}: baud rate {baud:?} is not a positive number (e.g. 57600, 115200, 921600)"
        )),
    }
}

fn validate(raw: RawConfig) -> Result<MonitorConfig, ConfigError> {
    let connect = normalise_connect(raw.connect.as_deref().unwrap_or(DEFAULT_CONNECT))
        .map_err(|reason| invalid("connect", reason))?;
    let mode = match raw.mode.as_deref() {
        None => Mode::Watch,
        Some(s) => parse_mode(s)?,
    };
    let profile = crate::monitor::profile::select(
        raw.profile
            .as_deref()
            .unwrap_or(crate::monitor::profile::REAL_PROFILE),
    )
    .map_err(|e| invalid("profile", e.to_string()))?;
    let response_text = raw.response.unwrap_or_else(|| DEFAULT_RESPONSE.to_owned());
    let response = parse_response(&response_text)?;
    let decision_log_level = match raw.decision_log.level.as_deref() {
        None => LogLevel::Event,
        Some(s) => parse_log_level(s)?,
    };
    let target_system =
        match raw.target_system {
            // The default vehicle is system 1 (ArduPilot's SYSID_THISMAV and PX4's
            // MAV_SYS_ID default): a stranger's heartbeat of another id heard first
            // must not decide which vehicle is served.
            None => Some(DEFAULT_TARGET_SYSTEM),
            Some(id) => Some(u8::try_from(id).ok().filter(|&id| id != 0).ok_or_else(|| {
                invalid("target_system", format!("must be in [1, 255], found {id}"))
            })?),
        };
    if let Some(g) = raw.mission.goal_enu_m
        && !g.iter().all(|v| v.is_finite() && v.abs() <= 100_000.0)
    {
        return Err(invalid(
            "mission.goal_enu_m",
            format!("must be finite and within 100 km of home, found {g:?}"),
        ));
    }
    let obstacle_radius_m = raw
        .mission
        .obstacle_radius_m
        .unwrap_or(DEFAULT_OBSTACLE_RADIUS_M);
    if !obstacle_radius_m.is_finite() || obstacle_radius_m <= 0.0 || obstacle_radius_m > 10_000.0 {
        return Err(invalid(
            "mission.obstacle_radius_m",
            format!("must be in (0, 10000] m, found {obstacle_radius_m}"),
        ));
    }
    let heartbeat_timeout_us = seconds_to_us(
        "link.heartbeat_timeout_s",
        raw.link
            .heartbeat_timeout_s
            .unwrap_or(DEFAULT_HEARTBEAT_TIMEOUT_S),
        0.1,
        600.0,
    )?;
    let recv_timeout_ms = match raw.link.recv_timeout_ms {
        None => DEFAULT_RECV_TIMEOUT_MS,
        Some(ms) => u64::try_from(ms)
            .ok()
            .filter(|ms| (1..=60_000).contains(ms))
            .ok_or_else(|| {
                invalid(
                    "link.recv_timeout_ms",
                    format!("must be in [1, 60000] ms, found {ms}"),
                )
            })?,
    };
    let s = &raw.streams;
    let streams = StreamIntervals {
        gps_raw_int_us: interval("streams.gps_raw_int_hz", s.gps_raw_int_hz, DEFAULT_GPS_HZ)?,
        global_position_int_us: interval(
            "streams.global_position_int_hz",
            s.global_position_int_hz,
            DEFAULT_GPS_HZ,
        )?,
        adsb_vehicle_us: interval("streams.adsb_vehicle_hz", s.adsb_vehicle_hz, DEFAULT_GPS_HZ)?,
        sim_state_us: interval("streams.sim_state_hz", s.sim_state_hz, DEFAULT_GPS_HZ)?,
        ekf_status_report_us: interval(
            "streams.ekf_status_report_hz",
            s.ekf_status_report_hz,
            DEFAULT_EKF_STATUS_HZ,
        )?,
        imu_us: interval("streams.imu_hz", s.imu_hz, DEFAULT_INERTIAL_HZ)?,
        attitude_us: interval("streams.attitude_hz", s.attitude_hz, DEFAULT_INERTIAL_HZ)?,
        scaled_pressure_us: interval(
            "streams.scaled_pressure_hz",
            s.scaled_pressure_hz,
            DEFAULT_INERTIAL_HZ,
        )?,
    };
    if streams.gps_raw_int_us.is_none() {
        return Err(invalid(
            "streams.gps_raw_int_hz",
            "must be > 0: each GNSS fix is a tick",
        ));
    }
    let ack_timeout_us = seconds_to_us(
        "commands.ack_timeout_s",
        raw.commands.ack_timeout_s.unwrap_or(DEFAULT_ACK_TIMEOUT_S),
        0.01,
        60.0,
    )?;
    let max_attempts = match raw.commands.max_attempts {
        None => DEFAULT_MAX_ATTEMPTS,
        Some(n) => u8::try_from(n)
            .ok()
            .filter(|n| (1..=10).contains(n))
            .ok_or_else(|| {
                invalid(
                    "commands.max_attempts",
                    format!("must be in [1, 10], found {n}"),
                )
            })?,
    };
    let d = &raw.detector;
    if let Some(h) = d.hazard
        && !(h.is_finite() && h > 0.0 && h < 1.0)
    {
        return Err(invalid(
            "detector.hazard",
            format!("must be in (0, 1), found {h}"),
        ));
    }
    let count = |key: &'static str, v: Option<i64>| -> Result<Option<u64>, ConfigError> {
        v.map(|n| {
            u64::try_from(n)
                .ok()
                .filter(|&n| n <= 1_000_000)
                .ok_or_else(|| invalid(key, format!("must be in [0, 1000000] ticks, found {n}")))
        })
        .transpose()
    };
    if let Some(p) = &d.primary
        && !PRIMARY_CHOICES.contains(&p.as_str())
    {
        return Err(invalid(
            "detector.primary",
            format!(
                "must be one of {} (the first is the default), found {p:?}{}",
                PRIMARY_CHOICES.join(", "),
                if p == "ins" {
                    " (ins is not offered alone: it latches with bocpd_dq as bocpd_dq|ins)"
                } else {
                    ""
                }
            ),
        ));
    }
    let detector = DetectorOverrides {
        primary: d.primary.clone(),
        hazard: d.hazard,
        tau: count("detector.tau", d.tau)?,
        warmup: count("detector.warmup", d.warmup)?,
    };
    Ok(MonitorConfig {
        connect,
        mode,
        response_text,
        response,
        model_dir: raw.model_dir,
        decision_log: raw.decision_log.path,
        decision_log_level,
        record: raw.record,
        signing_key: raw.signing_key,
        state_file: raw.state_file,
        target_system,
        goal_enu_m: raw.mission.goal_enu_m,
        obstacle_radius_m,
        heartbeat_timeout_us,
        recv_timeout_ms,
        streams,
        ack_timeout_us,
        max_attempts,
        detector,
        profile,
        profile_text: raw.profile,
    })
}

#[cfg(test)]
mod tests {

    #[test]
    fn the_primary_refusal_lists_every_choice_with_the_default_first_and_each_is_accepted() {
        let e = load("[detector]\nprimary = \"ins\"").unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("must be one of bocpd_dq|ins, bocpd_dq, bocpd, page_hinkley, threshold, lstm_ae (the first is the default), found \"ins\" (ins is not offered alone"),
            "{text}"
        );
        for p in PRIMARY_CHOICES {
            let cfg = load(&format!("[detector]\nprimary = {p:?}"));
            assert!(cfg.is_ok(), "{p}: {cfg:?}");
        }
    }

    #[test]
    fn a_toml_error_is_one_line_with_its_line_column_and_text() {
        let e = load("mode = \"watch\"\n\n[streams]\ngps_raw_int_hz = \"fast\"\n").unwrap_err();
        let text = e.to_string();
        assert!(!text.contains('\n') && !text.contains(" | "), "{text}");
        assert!(
            text.contains("line 4, column 18 (gps_raw_int_hz = \"fast\"): invalid type: string \"fast\", expected f64"),
            "{text}"
        );
        let e = load("[detectr]\nx = 1\n").unwrap_err();
        assert!(
            e.to_string()
                .contains("line 1, column 2 ([detectr]): unknown field `detectr`"),
            "{e}"
        );
    }

    #[test]
    fn the_default_state_file_follows_xdg_then_home() {
        use std::ffi::OsStr;
        let p = |x: Option<&str>, h: Option<&str>| {
            default_state_file_from(x.map(OsStr::new), h.map(OsStr::new))
        };
        assert_eq!(
            p(Some("/x/state"), Some("/home/u")),
            Some(PathBuf::from("/x/state/driftguard/state.json"))
        );
        assert_eq!(
            p(None, Some("/home/u")),
            Some(PathBuf::from("/home/u/.local/state/driftguard/state.json"))
        );
        assert_eq!(
            p(Some("relative"), Some("/home/u")),
            Some(PathBuf::from("/home/u/.local/state/driftguard/state.json")),
            "a relative XDG_STATE_HOME is ignored"
        );
        assert_eq!(p(None, None), None);
        assert_eq!(p(Some(""), Some("")), None);
    }

    use super::*;

    fn load(text: &str) -> Result<MonitorConfig, ConfigError> {
        MonitorConfig::from_toml(text, "test.toml", &Overrides::default())
    }

    #[test]
    fn the_profile_key_defaults_to_the_shipped_real_profile_and_names_itself_when_bad() {
        let real = load("").unwrap();
        assert_eq!(real.profile_text, None);
        assert_eq!(
            real.profile.as_ref().map(|p| p.name.as_str()),
            Some("real-default")
        );
        let sitl = load("profile = \"sitl\"").unwrap();
        assert_eq!(
            (sitl.profile, sitl.profile_text.as_deref()),
            (None, Some("sitl"))
        );
        let e = load("profile = \"/nonexistent/vehicle.json\"").unwrap_err();
        assert_eq!(key_of(&e), "profile");
        assert!(!e.to_string().contains('\n'), "{e}");
        let flag = MonitorConfig::from_toml(
            "profile = \"real\"",
            "test.toml",
            &Overrides {
                profile: Some("sitl".to_owned()),
                ..Overrides::default()
            },
        )
        .unwrap();
        assert_eq!(flag.profile, None, "the flag wins over the file");
    }

    fn key_of(e: &ConfigError) -> &'static str {
        match e {
            ConfigError::Invalid { key, .. } => key,
            other => panic!("not an Invalid error: {other:?}"),
        }
    }

    #[test]
    fn empty_file_gives_the_documented_defaults() {
        let c = load("").unwrap();
        assert_eq!(c, unreachable_defaults());
        assert_eq!(MonitorConfig::default(), c);
        assert_eq!(c.streams.gps_raw_int_us, Some(200_000));
        assert_eq!(c.heartbeat_timeout_us, 3_000_000);
    }

    #[test]
    fn full_file_parses() {
        let c = load(
            r#"
connect = "udpout:127.0.0.1:14551"
mode = "fly"
response = "ekf-source, mode:rtl"
target_system = 7
[decision_log]
path = "d.jsonl"
level = "tick"
[mission]
goal_enu_m = [1.0, 2.0, 3.0]
obstacle_radius_m = 8.0
[link]
heartbeat_timeout_s = 1.5
[streams]
sim_state_hz = 0
[commands]
max_attempts = 5
[detector]
hazard = 0.01
tau = 4
"#,
        )
        .unwrap();
        assert_eq!(c.mode, Mode::Fly);
        assert_eq!(c.response.spec(), "ekf-source,mode:RTL");
        assert_eq!(c.target_system, Some(7));
        assert_eq!(c.decision_log_level, LogLevel::Tick);
        assert_eq!(c.heartbeat_timeout_us, 1_500_000);
        assert_eq!(c.streams.sim_state_us, None);
        assert_eq!(c.streams.imu_us, Some(20_000), "50 Hz by default");
        assert_eq!(c.streams.attitude_us, Some(20_000));
        assert_eq!(c.streams.scaled_pressure_us, Some(20_000));
        let c2 = load("[streams]\nimu_hz = 0\nattitude_hz = 25\nscaled_pressure_hz = 0").unwrap();
        assert_eq!(c2.streams.imu_us, None, "0 = not requested");
        assert_eq!(c2.streams.attitude_us, Some(40_000));
        assert_eq!(c2.streams.scaled_pressure_us, None);
        assert_eq!(c.max_attempts, 5);
        assert_eq!(c.detector.tau, Some(4));
        assert_eq!(c.detector.warmup, None);
    }

    #[test]
    fn unknown_keys_refuse_to_start() {
        let e = load("conect = \"udpin:0.0.0.0:1\"").unwrap_err();
        assert!(matches!(e, ConfigError::Parse { .. }));
        let e = load("[streams]\ngps_hz = 5").unwrap_err();
        assert!(matches!(e, ConfigError::Parse { .. }));
        assert!(!e.to_string().contains('\n'));
    }

    #[test]
    fn invalid_values_name_their_key() {
        let cases = [
            ("mode = \"drive\"", "mode"),
            ("response = \"mode:warp\"", "response"),
            ("response = \"ekf\"", "response"),
            ("connect = \"http://x\"", "connect"),
            ("target_system = 0", "target_system"),
            ("target_system = 300", "target_system"),
            ("[streams]\ngps_raw_int_hz = 0", "streams.gps_raw_int_hz"),
            (
                "[streams]\nadsb_vehicle_hz = 100",
                "streams.adsb_vehicle_hz",
            ),
            ("[streams]\nimu_hz = 51", "streams.imu_hz"),
            ("[streams]\nattitude_hz = -1", "streams.attitude_hz"),
            (
                "[streams]\nscaled_pressure_hz = 1000",
                "streams.scaled_pressure_hz",
            ),
            (
                "[link]\nheartbeat_timeout_s = -1",
                "link.heartbeat_timeout_s",
            ),
            ("[link]\nrecv_timeout_ms = 0", "link.recv_timeout_ms"),
            (
                "[mission]\nobstacle_radius_m = 0",
                "mission.obstacle_radius_m",
            ),
            ("[mission]\ngoal_enu_m = [1e9, 0, 0]", "mission.goal_enu_m"),
            ("[commands]\nmax_attempts = 0", "commands.max_attempts"),
            ("[detector]\nhazard = 1.0", "detector.hazard"),
            ("[detector]\ntau = -1", "detector.tau"),
            ("[detector]\nprimary = \"best\"", "detector.primary"),
            ("[decision_log]\nlevel = \"all\"", "decision_log.level"),
        ];
        for (text, key) in cases {
            let e = load(text).unwrap_err();
            assert_eq!(key_of(&e), key, "{text}");
            assert!(e.to_string().starts_with(key), "{e}");
        }
    }

    #[test]
    fn flags_override_the_file_and_are_validated_too() {
        let o = Overrides {
            mode: Some("fly".to_owned()),
            response: Some("alarm".to_owned()),
            target_system: Some(3),
            ..Overrides::default()
        };
        let c = MonitorConfig::from_toml("mode = \"watch\"\nresponse = \"ekf-source\"", "t", &o)
            .unwrap();
        assert_eq!(c.mode, Mode::Fly);
        assert_eq!(c.response, Policy::alarm_only());
        assert_eq!(c.target_system, Some(3));
        let bad = Overrides {
            heartbeat_timeout_s: Some(0.0),
            ..Overrides::default()
        };
        let e = MonitorConfig::load(None, &bad).unwrap_err();
        assert_eq!(key_of(&e), "link.heartbeat_timeout_s");
    }

    #[test]
    fn connect_strings_are_checked_and_normalised() {
        let ok = [
            ("udpin:0.0.0.0:14550", "udpin:0.0.0.0:14550"),
            ("udpout:127.0.0.1:14551", "udpout:127.0.0.1:14551"),
            ("tcpin:0.0.0.0:5760", "tcpin:0.0.0.0:5760"),
            ("tcpout:localhost:5760", "tcpout:localhost:5760"),
            ("serial:/dev/ttyAMA0:921600", "serial:/dev/ttyAMA0:921600"),
            (" udpin:[::1]:14550 ", "udpin:[::1]:14550"),
            ("udpin:127.0.0.1:0", "udpin:127.0.0.1:0"),
            // MAVProxy / pymavlink spellings.
            ("udp:0.0.0.0:14550", "udpin:0.0.0.0:14550"),
            ("tcp:127.0.0.1:5760", "tcpout:127.0.0.1:5760"),
            ("/dev/ttyACM0,115200", "serial:/dev/ttyACM0:115200"),
        ];
        for (s, want) in ok {
            assert_eq!(normalise_connect(s).as_deref(), Ok(want), "{s}");
        }
        let bad = [
            ("udpin:0.0.0.0", "no port"),
            ("udpin:0.0.0.0:99999", "out of range"),
            ("udpout:127.0.0.1:0", "out of range 1..=65535"),
            ("udpin::14550", "no host"),
            ("tcpout:host:abc", "not a number"),
            ("serial:/dev/ttyS0:abc", "baud rate"),
            ("serial:/dev/ttyS0", "no baud rate"),
            ("serial::57600", "no device"),
            ("/dev/ttyS0", "serial:/dev/ttyS0:BAUD"),
            ("udpbcast:192.168.1.255:14550", "udpout:HOST:14550"),
            ("127.0.0.1:14550", "udpin:127.0.0.1:14550"),
            ("http://x", "unknown scheme"),
            ("", "no scheme"),
        ];
        for (s, want) in bad {
            let e = normalise_connect(s).unwrap_err();
            assert!(e.contains(want), "{s}: {e}");
            assert!(!e.contains('\n'), "{s}: {e}");
        }
    }

    #[test]
    fn connect_is_validated_when_the_config_loads() {
        let c = load("connect = \"udp:0.0.0.0:14550\"").unwrap();
        assert_eq!(c.connect, "udpin:0.0.0.0:14550");
        let o = Overrides {
            connect: Some("udpin:0.0.0.0:99999".to_owned()),
            ..Overrides::default()
        };
        let e = MonitorConfig::load(None, &o).unwrap_err();
        assert_eq!(key_of(&e), "connect");
        assert!(e.to_string().starts_with("connect: "), "{e}");
    }

    #[test]
    fn missing_file_is_one_io_error() {
        let e = MonitorConfig::load(
            Some(Path::new("/nonexistent/x.toml")),
            &Overrides::default(),
        )
        .unwrap_err();
        assert!(matches!(e, ConfigError::Io { .. }));
    }
}
