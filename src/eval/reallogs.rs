//! The monitor over real flight logs: each log's timeline through the daemon's core
//! and the real brain (the same door, pairing and tick as a live link and as
//! `driftguard replay`), nominal and with attacks written into its GNSS
//! ([`crate::logs::attack`]); per-run rows like `rehearse`'s and a batch summary over
//! a folder (detection within a window, delays, nominal false alarms, the `ins`
//! check's availability).
//!
//! This is the one part of `eval` that runs the daemon's core rather than the
//! in-process tick: a flight log enters through [`Core::on_telemetry`], as a tlog
//! or a live link does, so its results are the ones `driftguard replay` writes.

use crate::time::{MonitorUs, VehicleUs};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::daemon::{Brain, BrainConfig, BrainOutput, Core, CoreConfig, TickBrain, replay_into};
use crate::link::command::Completion;
use crate::link::replay::TimelineSource;
use crate::link::vocab::{SpoofingState, Telemetry};
use crate::logs::ImportedLog;
use crate::logs::attack::{LogAttack, inject};
use crate::monitor::decision_log::{DecisionLog, LogLevel};
use crate::monitor::watchdog::LinkState;

/// Why a log could not be run.
#[derive(Debug, thiserror::Error)]
pub enum RealLogError {
    /// The brain cannot be built.
    #[error(transparent)]
    Brain(#[from] crate::daemon::BrainError),
    /// The core failed.
    #[error(transparent)]
    Core(#[from] crate::daemon::DaemonError),
    /// The attack cannot be written into this log.
    #[error(transparent)]
    Attack(#[from] crate::logs::attack::AttackError),
    /// The log cannot be read.
    #[error(transparent)]
    Log(#[from] crate::logs::LogError),
    /// The vehicle profile does not hold for this log's IMU.
    #[error(transparent)]
    Profile(#[from] crate::monitor::ProfileError),
}

/// The primary IMU's rate over the log, Hz (0 without two samples).
#[must_use]
pub fn imu_rate_hz(log: &ImportedLog) -> f64 {
    match (log.imu.first(), log.imu.last()) {
        (Some(a), Some(b)) if b.time_us > a.time_us => {
            (log.imu.len() - 1) as f64 / (b.time_us.saturating_sub(a.time_us) as f64 * 1e-6)
        }
        _ => 0.0,
    }
}

/// One tick of a run, for the flight's picture.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TracePoint {
    /// The tick's time, µs (the fix's stamp).
    pub t_us: u64,
    /// The `ins` check ran on this tick.
    pub available: bool,
    /// Its statistic s_t (None while unavailable).
    pub statistic: Option<f64>,
    /// Horizontal distance between the GNSS fix and the companion filter's estimate, m.
    pub gnss_minus_inertial_m: Option<f64>,
    /// Which part of the statistic was the larger (`horizontal`, `velocity`,
    /// `vertical`).
    pub part: &'static str,
}

/// The brain, counting the ticks on which the `ins` check ran (and keeping a trace
/// when asked).
struct Counting {
    brain: TickBrain,
    ticks_available: u64,
    home: Option<(f64, f64)>,
    trace: Option<Vec<TracePoint>>,
}

impl Counting {
    fn record(&mut self, t: &Telemetry) {
        let Telemetry::GpsRaw(fix) = t else {
            return;
        };
        let Some(trace) = self.trace.as_mut() else {
            return;
        };
        let ins = self.brain.monitor().ins();
        let offset = match (self.home, ins.estimate(fix.time_us.as_us())) {
            (Some((lat0, lon0)), Some(e)) => {
                let (n, e_m) =
                    crate::link::vocab::north_east_m(lat0, lon0, fix.lat_deg, fix.lon_deg);
                Some((e_m - e.pos_enu_m[0]).hypot(n - e.pos_enu_m[1]))
            }
            _ => None,
        };
        trace.push(TracePoint {
            t_us: fix.time_us.as_us(),
            available: ins.status().is_available(),
            statistic: ins.statistic().filter(|s| s.is_finite()),
            gnss_minus_inertial_m: offset,
            part: ins.compared_part(),
        });
    }
}

impl Brain for Counting {
    fn describe(&self) -> String {
        self.brain.describe()
    }
    fn on_telemetry(&mut self, now_us: MonitorUs, t: &Telemetry, out: &mut BrainOutput) {
        let before = self.brain.ticks();
        self.brain.on_telemetry(now_us, t, out);
        if self.brain.ticks() > before {
            if self.brain.monitor().ins_status().is_available() {
                self.ticks_available += 1;
            }
            self.record(t);
        }
    }
    fn on_command_outcome(&mut self, now_us: MonitorUs, c: &Completion, out: &mut BrainOutput) {
        self.brain.on_command_outcome(now_us, c, out);
    }
    fn on_link_state(&mut self, now_us: MonitorUs, state: LinkState) {
        self.brain.on_link_state(now_us, state);
    }
    fn resume_gnss(&mut self, now_us: MonitorUs) -> bool {
        self.brain.resume_gnss(now_us)
    }
    fn spoofing_state(&self) -> SpoofingState {
        self.brain.spoofing_state()
    }
    fn ticks(&self) -> u64 {
        self.brain.ticks()
    }
}

/// One run of one log.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LogRun {
    /// The log's file name.
    pub log: String,
    /// The attack's label (`none` for the nominal run), e.g. `const-velocity 2 m/s`.
    pub attack: String,
    /// Seconds of 3-D fixes in the log.
    pub fix_span_s: f64,
    /// Ticks run (one per fix).
    pub ticks: u64,
    /// Of which with the `ins` check available.
    pub ticks_ins_available: u64,
    /// The onset, s after the first 3-D fix (attacked runs).
    pub onset_s: Option<f64>,
    /// The latching alarm, s after the first 3-D fix.
    pub alarm_s: Option<f64>,
    /// alarm − onset, s (negative: before the attack).
    pub delay_s: Option<f64>,
    /// |attacked fix − recorded fix| (horizontal) at the alarm, m.
    pub offset_at_alarm_m: Option<f64>,
    /// Per tick (only when asked for: [`run_log_traced`]).
    #[serde(skip)]
    pub trace: Vec<TracePoint>,
    /// The first 3-D fix's time on the timeline, µs (the origin of the seconds above).
    #[serde(skip)]
    pub first_fix_us: u64,
}

impl LogRun {
    /// The fraction of ticks with the `ins` check available.
    #[must_use]
    pub fn availability(&self) -> f64 {
        if self.ticks == 0 {
            0.0
        } else {
            self.ticks_ins_available as f64 / self.ticks as f64
        }
    }

    /// Detected: alarmed at or after the onset within `window_s`.
    #[must_use]
    pub fn detected_within(&self, window_s: f64) -> bool {
        self.delay_s.is_some_and(|d| (0.0..=window_s).contains(&d))
    }
}

/// Run `log` (attacked by `attack` if given) through the core and the brain.
///
/// # Errors
/// [`RealLogError`].
pub fn run_log(
    name: &str,
    log: &ImportedLog,
    brain_cfg: &BrainConfig,
    core_cfg: &CoreConfig,
    attack: Option<(&str, &LogAttack)>,
) -> Result<LogRun, RealLogError> {
    run(name, log, brain_cfg, core_cfg, attack, false)
}

/// As [`run_log`], keeping the per-tick trace ([`LogRun::trace`]).
///
/// # Errors
/// [`RealLogError`].
pub fn run_log_traced(
    name: &str,
    log: &ImportedLog,
    brain_cfg: &BrainConfig,
    core_cfg: &CoreConfig,
    attack: Option<(&str, &LogAttack)>,
) -> Result<LogRun, RealLogError> {
    run(name, log, brain_cfg, core_cfg, attack, true)
}

fn run(
    name: &str,
    log: &ImportedLog,
    brain_cfg: &BrainConfig,
    core_cfg: &CoreConfig,
    attack: Option<(&str, &LogAttack)>,
    traced: bool,
) -> Result<LogRun, RealLogError> {
    if let Some(p) = &brain_cfg.profile
        && !log.imu.is_empty()
    {
        p.check_imu_rate(imu_rate_hz(log))?;
    }
    let mut log_run = log.clone();
    let injected = match attack {
        Some((_, a)) => Some(inject(&mut log_run, a)?),
        None => None,
    };
    let timeline = log_run.timeline();
    let first_fix_log_us = crate::logs::attack::first_fix_us(log);
    // The timeline may move the log's clock (a UNIX-stamped ULog): measure times on
    // the timeline's own first 3-D fix.
    let first_fix_us = timeline.iter().find_map(|r| match &r.telemetry {
        Telemetry::GpsRaw(f) if f.fix_type.is_3d() => Some(f.time_us.as_us()),
        _ => None,
    });
    let shift_us = first_fix_log_us
        .zip(first_fix_us)
        .map_or(0, |(a, b)| a.saturating_sub(b));
    let brain = Counting {
        brain: TickBrain::from_config(brain_cfg)?.with_home_from_first_fix(true),
        ticks_available: 0,
        home: log.home().map(|(_, h)| (h.lat_deg, h.lon_deg)),
        trace: traced.then(Vec::new),
    };
    let cfg = CoreConfig {
        passive: true,
        readiness: None,
        ..core_cfg.clone()
    };
    let mut core = Core::new(
        cfg,
        brain,
        DecisionLog::new(Box::new(std::io::sink()), LogLevel::Event),
    )?;
    replay_into(&mut TimelineSource::new(timeline), &mut core)?;
    let counting = core.brain();
    let t0 = first_fix_us.unwrap_or(0);
    let secs = |t_us: u64| (t_us as f64 - t0 as f64) * 1e-6;
    let alarm_us = counting
        .brain
        .monitor()
        .first_alarm_us()
        .map(VehicleUs::as_us);
    let onset_s = injected.map(|i| secs(i.onset_us.saturating_sub(shift_us)));
    let alarm_s = alarm_us.map(secs);
    let offset_at_alarm_m = match (alarm_us, attack) {
        (Some(t), Some(_)) => Some(offset_at(log, &log_run, t + shift_us)),
        _ => None,
    };
    Ok(LogRun {
        log: name.to_owned(),
        attack: attack.map_or_else(|| "none".to_owned(), |(label, _)| label.to_owned()),
        fix_span_s: log.fix_span_s(),
        ticks: counting.brain.ticks(),
        ticks_ins_available: counting.ticks_available,
        onset_s,
        alarm_s,
        delay_s: onset_s.zip(alarm_s).map(|(o, a)| a - o),
        offset_at_alarm_m,
        trace: counting.trace.clone().unwrap_or_default(),
        first_fix_us: t0,
    })
}

/// The horizontal distance between the attacked and the recorded fix at or just
/// before `t_us` (log clock), m.
fn offset_at(before: &ImportedLog, after: &ImportedLog, t_us: u64) -> f64 {
    let k = before
        .gnss
        .partition_point(|f| f.time_us <= VehicleUs::from_us(t_us))
        .saturating_sub(1);
    match (before.gnss.get(k), after.gnss.get(k)) {
        (Some(a), Some(b)) => {
            let (n, e) =
                crate::link::vocab::north_east_m(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg);
            n.hypot(e)
        }
        _ => 0.0,
    }
}

/// The flight logs in `dir` (.bin, .BIN, .ulg), sorted by name.
///
/// # Errors
/// [`std::io::Error`] when the folder cannot be read.
pub fn logs_in(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "bin" | "ulg"))
        })
        .collect();
    out.sort();
    Ok(out)
}

/// One attack of a batch: its label and definition.
pub type BatchAttack = (String, LogAttack);

/// The attack `kind` of size `drag` m/s (const-velocity), `jump` m (jump) or
/// `ramp` m/s² (ramp), east, from `onset_s` after the first 3-D fix, with its label
/// (e.g. `const-velocity 2 m/s`). Every size must be valid (the spoofer checks them
/// all, whichever the kind uses).
#[must_use]
pub fn labelled_attack(
    kind: driftguard_sitl::gnss::spoofer::AttackKind,
    drag: f64,
    jump: f64,
    ramp: f64,
    onset_s: f64,
) -> BatchAttack {
    use driftguard_sitl::gnss::spoofer::{AttackKind, AttackParams};
    let params = AttackParams {
        velocity_enu_m_s: [drag, 0.0, 0.0],
        jump_offset_enu_m: [jump, 0.0, 0.0],
        ramp_accel_m_s2: ramp,
        ..AttackParams::default()
    };
    let label = match kind {
        AttackKind::ConstVelocity => format!("{} {drag} m/s", kind.name()),
        AttackKind::Jump => format!("{} {jump} m", kind.name()),
        AttackKind::Ramp => format!("{} {ramp} m/s2", kind.name()),
        k => k.name().to_owned(),
    };
    (
        label,
        LogAttack {
            kind,
            onset_after_first_fix_s: onset_s,
            params,
        },
    )
}

/// A batch over several logs: every log nominal, then under every attack.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct BatchReport {
    /// Every run.
    pub runs: Vec<LogRun>,
    /// The detection window, s.
    pub window_s: f64,
    /// Per attack (and `none`): the summary.
    pub summary: Vec<BatchSummary>,
    /// Logs that could not be run, with the reason.
    pub skipped: Vec<(String, String)>,
}

/// The summary of one attack over the logs.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct BatchSummary {
    /// The attack's label (`none`: nominal).
    pub attack: String,
    /// Logs run.
    pub logs: usize,
    /// Nominal: logs that alarmed at all. Attacked: logs that alarmed before the onset.
    pub false_alarms: usize,
    /// Attacked: alarmed within the window after the onset.
    pub detected: usize,
    /// `detected / logs`.
    pub detected_fraction: f64,
    /// Median delay of the detected, s.
    pub median_delay_s: Option<f64>,
    /// The `ins` check's availability over all the ticks of these runs.
    pub availability: f64,
}

/// Summarise `runs` of one attack label.
#[must_use]
pub fn summarise(label: &str, runs: &[&LogRun], window_s: f64) -> BatchSummary {
    let nominal = label == "none";
    let false_alarms = runs
        .iter()
        .filter(|r| {
            if nominal {
                r.alarm_s.is_some()
            } else {
                r.delay_s.is_some_and(|d| d < 0.0)
            }
        })
        .count();
    let mut delays: Vec<f64> = runs
        .iter()
        .filter(|r| r.detected_within(window_s))
        .filter_map(|r| r.delay_s)
        .collect();
    delays.sort_by(f64::total_cmp);
    let detected = if nominal { 0 } else { delays.len() };
    let (ticks, avail) = runs.iter().fold((0u64, 0u64), |(t, a), r| {
        (t + r.ticks, a + r.ticks_ins_available)
    });
    BatchSummary {
        attack: label.to_owned(),
        logs: runs.len(),
        false_alarms,
        detected,
        detected_fraction: if runs.is_empty() || nominal {
            0.0
        } else {
            detected as f64 / runs.len() as f64
        },
        median_delay_s: delays.get(delays.len() / 2).copied(),
        availability: if ticks == 0 {
            0.0
        } else {
            avail as f64 / ticks as f64
        },
    }
}

/// Run every log of `paths` nominal and under each attack.
#[must_use]
pub fn batch(
    paths: &[PathBuf],
    brain_cfg: &BrainConfig,
    core_cfg: &CoreConfig,
    attacks: &[BatchAttack],
    window_s: f64,
) -> BatchReport {
    let mut runs = Vec::new();
    let mut skipped = Vec::new();
    for path in paths {
        let name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        let log = match crate::logs::open(path) {
            Ok(l) => l,
            Err(e) => {
                skipped.push((name, e.to_string()));
                continue;
            }
        };
        let cases = std::iter::once(None).chain(attacks.iter().map(|(l, a)| Some((l.as_str(), a))));
        for case in cases {
            match run_log(&name, &log, brain_cfg, core_cfg, case) {
                Ok(r) => runs.push(r),
                Err(e) => skipped.push((
                    format!("{name} ({})", case.map_or("none", |c| c.0)),
                    e.to_string(),
                )),
            }
        }
    }
    let labels: Vec<String> = std::iter::once("none".to_owned())
        .chain(attacks.iter().map(|(l, _)| l.clone()))
        .collect();
    let summary = labels
        .iter()
        .map(|l| {
            let of: Vec<&LogRun> = runs.iter().filter(|r| &r.attack == l).collect();
            summarise(l, &of, window_s)
        })
        .collect();
    BatchReport {
        runs,
        window_s,
        summary,
        skipped,
    }
}

/// The rows of `runs` as a table (times in seconds after the first 3-D fix).
#[must_use]
pub fn table(runs: &[LogRun]) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<44} {:<22} {:>6} {:>6} {:>7} {:>7} {:>7} {:>9}",
        "log", "attack", "fix s", "ins %", "onset", "alarm", "delay", "offset@al"
    );
    let s =
        |v: Option<f64>, unit: &str| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.1}{unit}"));
    for r in runs {
        let _ = writeln!(
            out,
            "{:<44} {:<22} {:>6.0} {:>6.0} {:>7} {:>7} {:>7} {:>9}",
            r.log,
            r.attack,
            r.fix_span_s,
            100.0 * r.availability(),
            s(r.onset_s, "s"),
            s(r.alarm_s, "s"),
            s(r.delay_s, "s"),
            s(r.offset_at_alarm_m, "m"),
        );
    }
    out
}

/// The summary as a table.
#[must_use]
pub fn summary_table(report: &BatchReport) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<22} {:>5} {:>12} {:>16} {:>12} {:>7}",
        "attack",
        "logs",
        "false alarms",
        format!("detected ≤{:.0}s", report.window_s),
        "median delay",
        "ins %"
    );
    for s in &report.summary {
        let _ = writeln!(
            out,
            "{:<22} {:>5} {:>12} {:>16} {:>12} {:>7.0}",
            s.attack,
            s.logs,
            s.false_alarms,
            if s.attack == "none" {
                "-".to_owned()
            } else {
                format!("{} ({:.0} %)", s.detected, 100.0 * s.detected_fraction)
            },
            s.median_delay_s
                .map_or_else(|| "-".to_owned(), |d| format!("{d:.1} s")),
            100.0 * s.availability,
        );
    }
    out
}
