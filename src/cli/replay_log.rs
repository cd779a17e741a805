//! `driftguard replay FILE.bin|FILE.ulg`: an autopilot's own flight log (ArduPilot
//! DataFlash, PX4 ULog) read into the link's vocabulary ([`crate::logs`]) and run
//! through the same door, core, brain and decision log as a live link
//! ([`crate::daemon::Core::on_telemetry`], over the log's timeline: what the autopilot
//! would have streamed). `--import-counts` prints what the reader saw as one JSON
//! object (`scripts/logs_crosscheck.py` compares it with pymavlink and pyulog);
//! `--export-tlog` writes the timeline as the tlog a ground station would have
//! recorded, so the live path can be run on the same data.
//!
//! A flight log is replayed in watch mode unless `--mode` says otherwise (the
//! autopilot flew it, not the companion), passively (nothing can be asked of a log).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context as _;

use super::replay::ReplayArgs;
use crate::logs::{ImportCounts, ImportedLog};

/// Whether `path` is a flight log (by its first bytes, else by its extension), to be
/// read by [`crate::logs`] rather than as a tlog.
#[must_use]
pub fn is_flight_log(path: &Path) -> bool {
    let mut head = [0u8; 16];
    let n = std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read(&mut f, &mut head))
        .unwrap_or(0);
    if crate::logs::sniff(head.get(..n).unwrap_or_default()).is_some() {
        return true;
    }
    matches!(
        path.extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref(),
        Some("bin" | "ulg")
    )
}

/// Run `driftguard replay` on a flight log.
///
/// # Errors
/// When the file cannot be read or is no readable log (naming the format seen), or an
/// output cannot be written.
pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    let log = crate::logs::open(&args.file).with_context(|| args.file.display().to_string())?;
    if args.import_counts {
        println!("{}", counts_json(&args.file, &log));
        return Ok(());
    }
    print!("{}", report(&args.file, &log));
    let timeline = log.timeline();
    if let Some(path) = &args.export_tlog {
        let file = std::fs::File::create(path)
            .with_context(|| format!("--export-tlog {}", path.display()))?;
        let counts = crate::link::export::write_tlog(
            &timeline,
            crate::logs::timeline::LOG_SYSTEM_ID,
            std::io::BufWriter::new(file),
        )
        .with_context(|| format!("--export-tlog {}", path.display()))?;
        println!(
            "exported {} MAVLink frames to {} ({} records not written)",
            counts.frames,
            path.display(),
            counts.not_written
        );
    }
    if let Some(path) = &args.decision_log {
        let line = decisions(args, timeline, path)?;
        println!("{line}");
    }
    Ok(())
}

/// The monitor's core over `timeline`, writing the decision log to `path`.
///
/// # Errors
/// Bad config/model (naming the key), or the decision log cannot be written.
pub fn decisions(
    args: &ReplayArgs,
    timeline: Vec<crate::link::vocab::TimedTelemetry>,
    path: &Path,
) -> anyhow::Result<String> {
    let mut source = crate::link::replay::TimelineSource::new(timeline);
    let args = ReplayArgs {
        mode: Some(args.mode.clone().unwrap_or_else(|| "watch".to_owned())),
        ..args.clone()
    };
    super::replay::replay_source_decisions(&args, path, &mut source, true)
}

fn counts_json(path: &Path, log: &ImportedLog) -> String {
    let c: &ImportCounts = &log.counts;
    let instances: serde_json::Map<String, serde_json::Value> = c
        .instances
        .iter()
        .map(|(k, m)| {
            let per: serde_json::Map<String, serde_json::Value> = m
                .iter()
                .map(|(i, n)| (i.to_string(), (*n).into()))
                .collect();
            (k.clone(), per.into())
        })
        .collect();
    serde_json::json!({
        "file": path.display().to_string(),
        "format": log.format.name(),
        "firmware": log.firmware,
        "records": c.records,
        "instances": instances,
        "skipped_bytes": c.skipped_bytes,
        "unknown_type": c.unknown_type,
        "bad_records": c.bad_records,
        "rejected_values": c.rejected_values,
        "truncated": c.truncated,
    })
    .to_string()
}

/// Median interval of a time series as a rate (Hz), 0 with fewer than two samples.
fn rate_hz(times_us: impl Iterator<Item = u64>) -> f64 {
    let t: Vec<u64> = times_us.collect();
    let mut dt: Vec<u64> = t
        .windows(2)
        .filter_map(|w| w[1].checked_sub(w[0]))
        .collect();
    if dt.is_empty() {
        return 0.0;
    }
    dt.sort_unstable();
    let m = dt[dt.len() / 2];
    if m == 0 { 0.0 } else { 1e6 / m as f64 }
}

/// The human-readable import report.
#[must_use]
pub fn report(path: &Path, log: &ImportedLog) -> String {
    let mut out = String::new();
    let c = &log.counts;
    let _ = writeln!(
        out,
        "replay {} ({} log{})",
        path.display(),
        log.format.name(),
        log.firmware
            .as_deref()
            .map_or_else(String::new, |f| format!(", {f}"))
    );
    let n = |k: &str| c.records.get(k).copied().unwrap_or(0);
    let _ = writeln!(
        out,
        "records (all instances): imu {}, gnss {}, attitude {}, baro {}",
        n("imu"),
        n("gnss"),
        n("attitude"),
        n("baro")
    );
    let _ = writeln!(
        out,
        "primary instance: imu {} at {:.0} Hz, gnss {} at {:.1} Hz, attitude {} at {:.0} Hz, baro {} at {:.0} Hz",
        log.imu.len(),
        rate_hz(log.imu.iter().map(|r| r.time_us)),
        log.gnss.len(),
        rate_hz(log.gnss.iter().map(|r| r.time_us)),
        log.attitude.len(),
        rate_hz(log.attitude.iter().map(|r| r.time_us)),
        log.baro.len(),
        rate_hz(log.baro.iter().map(|r| r.time_us)),
    );
    let fixes_3d = log.gnss.iter().filter(|f| f.fix_type.is_3d()).count();
    let _ = writeln!(
        out,
        "gnss: {fixes_3d} 3-D fixes over {:.1} s; modes {}; arming changes {}; origin {}",
        log.fix_span_s(),
        log.modes.len(),
        log.armed.len(),
        log.origin.map_or_else(
            || "none (home = the first 3-D fix)".to_owned(),
            |o| format!("{:.7}, {:.7}, {:.1} m", o.lat_deg, o.lon_deg, o.alt_msl_m)
        )
    );
    let _ = writeln!(
        out,
        "damage: {} bytes skipped, {} records of unknown type, {} bad records, {} values rejected{}",
        c.skipped_bytes,
        c.unknown_type,
        c.bad_records,
        c.rejected_values,
        if c.truncated {
            "; the file ends inside a record"
        } else {
            ""
        }
    );
    out
}
