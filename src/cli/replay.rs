//! `driftguard replay FILE`: a tlog here; a flight log (.bin, .ulg) in
//! [`super::replay_log`]. Decode a recorded tlog through the telemetry layer
//! (the same conversion as a live link) and report what it holds: decoded messages by
//! type, skipped frames by reason, validation rejections, and the GNSS fixes seen.
//!
//! The loop is [`driftguard::link::replay::replay`](crate::link::replay::replay) with a
//! [`TelemetryTap`] sink. With `--decision-log FILE` a second pass runs the monitor's
//! core over every record through the same loop ([`crate::daemon::replay_into`]: the same decoder,
//! watchdog, command protocol and tick as the live daemon, at the record times) and
//! writes the decision log: replaying a `driftguard monitor --record` tlog with the
//! monitor's configuration gives the live run's decision log byte for byte.
//!
//! Logs without HOME_POSITION (the real logs in `../shared/data/tlogs/` but ardusub) use
//! their first 3-D fix as home; logs without ADS-B run with the tick's virtual
//! obstacle (see [`crate::monitor::tick`]).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context as _;

use crate::link::replay::{ReplayCounts, ReplayError, TelemetryTap, replay};
use crate::link::tlog::TlogReader;
use crate::link::vocab::TargetSystem;

/// Arguments of `driftguard replay`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ReplayArgs {
    /// The recording to replay: a tlog (8-byte big-endian µs timestamp + raw MAVLink
    /// frame per record), an ArduPilot DataFlash log (.bin) or a PX4 ULog (.ulg).
    pub file: PathBuf,
    /// System id of the vehicle to follow (default: the first autopilot heard for the report, system 1 for the decision log, as `monitor`).
    #[arg(long, value_name = "SYSID")]
    pub target_system: Option<u8>,
    /// Also print every GNSS fix (time, fix type, position, satellites, accuracy).
    #[arg(long)]
    pub fixes: bool,
    /// Run the monitor's tick over the log and write its decision log here.
    #[arg(long, value_name = "FILE")]
    pub decision_log: Option<PathBuf>,
    /// Decision log level: event or tick (as `monitor`; default: the config's, event).
    #[arg(long, value_name = "event|tick")]
    pub decision_log_level: Option<String>,
    /// Monitor config file (as `monitor --config`): mode, response, model, detector.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Mode the log was flown in (as `monitor --mode`).
    #[arg(long, value_name = "fly|watch")]
    pub mode: Option<String>,
    /// Response policy (as `monitor --response`).
    #[arg(long, value_name = "POLICY")]
    pub response: Option<String>,
    /// Model directory (as `monitor --model`).
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// Vehicle profile of the `ins` check (as `monitor --profile`): `real` (the
    /// shipped real-vehicle profile), `sitl` (the model's table, the simulator's
    /// sensors: for tlogs recorded from `driftguard-sitl`), or a file written by
    /// `driftguard calibrate --logs`. Default: `real`.
    #[arg(long, value_name = "real|sitl|FILE")]
    pub profile: Option<String>,
    /// A flight log (.bin, .ulg): print what the reader saw (records per channel and
    /// instance, damage) as one JSON object, and stop.
    #[arg(long)]
    pub import_counts: bool,
    /// A flight log (.bin, .ulg): write what the autopilot would have streamed for it
    /// (HEARTBEAT, HOME_POSITION, GPS_RAW_INT, HIGHRES_IMU, ATTITUDE, SCALED_PRESSURE,
    /// GLOBAL_POSITION_INT where the log has the autopilot's estimate)
    /// as a tlog here.
    #[arg(long, value_name = "FILE")]
    pub export_tlog: Option<PathBuf>,
    /// A flight log or a folder of them: write this attack into the GNSS (drift,
    /// const-velocity, ramp, altitude, jump, smooth-drift, replay, time-push) and
    /// report the nominal and the attacked run; for a folder, the default set is
    /// const-velocity 1, 2 and 5 m/s and a 50 m jump.
    #[arg(long, value_name = "ATTACK")]
    pub attack: Option<driftguard_sitl::gnss::spoofer::AttackKind>,
    /// The attack's onset, seconds after the log's first 3-D fix.
    #[arg(long, value_name = "S", default_value_t = 45.0)]
    pub onset: f64,
    /// const-velocity: the drag's speed (east), m/s; ramp: its direction.
    #[arg(long, value_name = "M/S", default_value_t = 2.0)]
    pub drag: f64,
    /// jump: the offset (east), m.
    #[arg(long, value_name = "M", default_value_t = 50.0)]
    pub jump: f64,
    /// ramp: the drag's acceleration, m/s².
    #[arg(long, value_name = "M/S2", default_value_t = 0.05)]
    pub ramp: f64,
    /// Detected = alarmed within this many seconds of the onset.
    #[arg(long, value_name = "S", default_value_t = 15.0)]
    pub window: f64,
    /// A flight log: draw its run (the attacked one with `--attack`) to this PNG: the
    /// `ins` statistic against its calibrated level, |GNSS − inertial|, the check's
    /// availability, the onset and the alarm.
    #[arg(long, value_name = "PNG")]
    pub plot: Option<PathBuf>,
    /// A flight log: write its run's ticks (the attacked one with `--attack`) as CSV
    /// here: time after the first 3-D fix, the check's availability, the `ins`
    /// statistic, |GNSS − inertial|, the statistic's larger part.
    #[arg(long, value_name = "CSV")]
    pub trace: Option<PathBuf>,
    /// Write the runs and the summary as JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

impl ReplayArgs {
    /// The vehicle profile `--profile` selects (default: the shipped real one;
    /// a config file's `profile` key is read by the replay itself, through
    /// [`crate::config::MonitorConfig`]).
    ///
    /// # Errors
    /// A profile file that cannot be read or is not a profile.
    pub fn vehicle_profile(
        &self,
    ) -> Result<Option<crate::monitor::VehicleProfile>, crate::monitor::ProfileError> {
        crate::monitor::profile::select(
            self.profile
                .as_deref()
                .unwrap_or(crate::monitor::profile::REAL_PROFILE),
        )
    }
}

/// Run `driftguard replay`.
///
/// # Errors
/// When the file cannot be opened or read, holds no MAVLink record at all (empty, a
/// CSV, random bytes), or the decision log cannot be written (said first). Bad content
/// among good records is counted, never an error.
pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    // An unwritable decision log is said before anything is printed, not after the
    // whole report.
    if let Some(path) = &args.decision_log {
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("--decision-log {}", path.display()))?;
    }
    if args.file.is_dir() {
        return super::replay_log::run_batch(&args);
    }
    if super::replay_log::is_flight_log(&args.file) {
        return super::replay_log::run(&args);
    }
    if args.import_counts || args.export_tlog.is_some() {
        anyhow::bail!(
            "{}: --import-counts and --export-tlog read a flight log (.bin, .ulg), not a tlog",
            args.file.display()
        );
    }
    let (summary, fixes) = replay_file(&args)?;
    if summary.records == 0 {
        let bytes = std::fs::metadata(&args.file).map_or(0, |m| m.len());
        anyhow::bail!(
            "{}: no MAVLink record in {bytes} bytes (an empty file, or not a tlog: replay reads \
             the `--record` of a monitor or a ground station's .tlog)",
            args.file.display()
        );
    }
    print!("{}", report(&args, &summary, &fixes));
    if let Some(path) = &args.decision_log {
        let line = replay_decisions(&args, path)?;
        println!("{line}");
    }
    Ok(())
}

/// The second pass: the monitor's core over the log, writing the decision log to
/// `path`. Returns a one-line summary.
///
/// # Errors
/// Bad config/model (naming the key), or the files cannot be read/written.
pub fn replay_decisions(args: &ReplayArgs, path: &std::path::Path) -> anyhow::Result<String> {
    // A third party's log is replayed passively: its autopilot was never asked for
    // anything, so no request can time out.
    let ours = crate::link::replay::recorded_by_companion(&mut TlogReader::open(&args.file)?)
        .with_context(|| format!("reading {}", args.file.display()))?;
    let mut reader = TlogReader::open(&args.file)?;
    replay_source_decisions(args, path, &mut reader, !ours)
}

/// The monitor's core over any record source (a tlog, a flight log's timeline),
/// writing the decision log to `path`; `passive`: nothing is asked of the autopilot.
/// Returns a one-line summary.
///
/// # Errors
/// Bad config/model (naming the key), or the files cannot be read/written.
pub fn replay_source_decisions<S: crate::link::replay::RecordSource>(
    args: &ReplayArgs,
    path: &std::path::Path,
    source: &mut S,
    passive: bool,
) -> anyhow::Result<String> {
    use crate::config::{MonitorConfig, Overrides};
    use crate::daemon::{Brain, Core, TickBrain, replay_into};
    use crate::monitor::decision_log::DecisionLog;
    let overrides = Overrides {
        mode: args.mode.clone(),
        response: args.response.clone(),
        model_dir: args.model.clone(),
        decision_log: Some(path.to_owned()),
        decision_log_level: args.decision_log_level.clone(),
        target_system: args.target_system,
        profile: args.profile.clone(),
        ..Overrides::default()
    };
    let cfg = MonitorConfig::load(args.config.as_deref(), &overrides)?;
    let brain_cfg = super::monitor::brain_config(&cfg);
    let brain = TickBrain::from_config(&brain_cfg)?.with_home_from_first_fix(true);
    let log = DecisionLog::create_truncating(path, cfg.decision_log_level)?;
    let core_cfg = crate::daemon::CoreConfig {
        passive,
        ..super::monitor::core_config(&cfg)
    };
    let mut core = Core::new(core_cfg, brain, log)?;
    let counts = replay_into(source, &mut core)
        .with_context(|| format!("replaying {}", args.file.display()))?;
    let brain = core.brain();
    Ok(format!(
        "decision log {}: {} lines; {} records, {} ticks, {} fixes before home, alarm {}{}; {} IMU samples to the monitor, ins {}",
        path.display(),
        core.log_lines(),
        counts.records,
        brain.ticks(),
        brain.fixes_before_home(),
        brain.monitor().latched(),
        brain
            .monitor()
            .first_alarm_us()
            .map_or_else(String::new, |t| format!(" at t_us {t}")),
        brain.inertial_stats().imu_pushed,
        match brain.monitor().ins_status() {
            crate::monitor::InsStatus::Available => "available".to_owned(),
            crate::monitor::InsStatus::Unavailable(why) => format!("unavailable ({why})"),
        },
    ))
}

/// Replay `args.file` and return the counts and fixes.
///
/// # Errors
/// When the file cannot be opened or read.
pub fn replay_file(args: &ReplayArgs) -> anyhow::Result<(ReplayCounts, TelemetryTap)> {
    let mut reader = TlogReader::open(&args.file)?;
    let target = args
        .target_system
        .map_or(TargetSystem::FirstAutopilot, TargetSystem::Fixed);
    let mut fixes = TelemetryTap::new(target);
    let summary = replay(&mut reader, &mut fixes)
        .map_err(|e| match e {
            ReplayError::Read(e) => e,
            ReplayError::Sink(never) => match never {},
        })
        .with_context(|| format!("replaying {}", args.file.display()))?;
    Ok((summary, fixes))
}

fn seconds(us: u64, origin_us: u64) -> f64 {
    us.saturating_sub(origin_us) as f64 * 1e-6
}

/// The human-readable report (deterministic: sorted maps, fixed formats).
#[must_use]
pub fn report(args: &ReplayArgs, s: &ReplayCounts, fixes: &TelemetryTap) -> String {
    let mut out = String::new();
    let (t0, t1) = s.time_span_us.unwrap_or((0, 0));
    let _ = writeln!(out, "replay {}", args.file.display());
    let _ = writeln!(
        out,
        "records: {} decoded over {:.1} s; target system: {}; record timestamps going backwards: {}",
        s.records,
        seconds(t1, t0),
        fixes
            .target_system()
            .map_or_else(|| "none heard".to_owned(), |id| id.to_string()),
        s.timestamps_backwards,
    );
    let _ = writeln!(out, "decoded messages by type:");
    for (name, n) in &fixes.decode_stats().messages {
        let _ = writeln!(out, "  {name:<32} {n:>8}");
    }
    let _ = writeln!(out, "telemetry for the tick:");
    if fixes.decode_stats().telemetry.is_empty() {
        let _ = writeln!(out, "  none");
    }
    for (kind, n) in &fixes.decode_stats().telemetry {
        let _ = writeln!(out, "  {kind:<32} {n:>8}");
    }
    let _ = writeln!(
        out,
        "not for the tick: {} ignored (target system), {} from other systems",
        fixes.decode_stats().ignored,
        fixes.decode_stats().other_system
    );
    let _ = writeln!(out, "rejected by validation:");
    if fixes.decode_stats().rejected.is_empty() {
        let _ = writeln!(out, "  none");
    }
    for (reason, n) in &fixes.decode_stats().rejected {
        let _ = writeln!(out, "  {reason:<32} {n:>8}");
    }
    for (t, msg) in fixes.rejections.iter().take(5) {
        let _ = writeln!(out, "    at +{:.3} s: {msg}", seconds(*t, t0));
    }
    let _ = writeln!(out, "skipped by the tlog reader:");
    for (reason, n) in s.skipped.by_reason() {
        let _ = writeln!(out, "  {reason:<32} {n:>8}");
    }
    let types: Vec<String> = fixes
        .fix_types
        .iter()
        .map(|(k, n)| format!("{k} {n}"))
        .collect();
    let _ = writeln!(
        out,
        "gps fixes: {} ({})",
        fixes.fixes.len(),
        if types.is_empty() {
            "none".to_owned()
        } else {
            types.join(", ")
        }
    );
    let first = fixes.fixes_3d().next();
    let last = fixes.fixes_3d().last();
    if let (Some(a), Some(b), Some((la0, la1, lo0, lo1))) = (first, last, fixes.bounds_3d()) {
        let _ = writeln!(
            out,
            "  first 3d fix at +{:.1} s: {:.7}, {:.7}, {:.1} m MSL",
            seconds(a.now_us, t0),
            a.fix.lat_deg,
            a.fix.lon_deg,
            a.fix.alt_msl_m
        );
        let _ = writeln!(
            out,
            "  last 3d fix at +{:.1} s: {:.7}, {:.7}, {:.1} m MSL",
            seconds(b.now_us, t0),
            b.fix.lat_deg,
            b.fix.lon_deg,
            b.fix.alt_msl_m
        );
        let _ = writeln!(
            out,
            "  3d fixes span lat [{la0:.7}, {la1:.7}], lon [{lo0:.7}, {lo1:.7}]"
        );
    }
    if args.fixes {
        let _ = writeln!(
            out,
            "  {:>10} {:>9} {:>12} {:>12} {:>9} {:>4} {:>6} {:>8}",
            "t_s", "fix", "lat_deg", "lon_deg", "alt_m", "sats", "hdop", "h_acc_m"
        );
        for f in &fixes.fixes {
            let opt = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.2}"));
            let _ = writeln!(
                out,
                "  {:>10.3} {:>9} {:>12.7} {:>12.7} {:>9.2} {:>4} {:>6} {:>8}",
                seconds(f.now_us, t0),
                f.fix.fix_type.name(),
                f.fix.lat_deg,
                f.fix.lon_deg,
                f.fix.alt_msl_m,
                f.fix
                    .satellites_visible
                    .map_or_else(|| "-".to_owned(), |n| n.to_string()),
                opt(f.fix.hdop),
                opt(f.fix.h_acc_m),
            );
        }
    }
    out
}
