//! `driftguard replay FILE.tlog`: decode a recorded tlog through the telemetry layer
//! (the same conversion as a live link) and report what it holds: decoded messages by
//! type, skipped frames by reason, validation rejections, and the GNSS fixes seen.
//!
//! The loop is [`driftguard::link::replay::replay`](crate::link::replay::replay) with a
//! [`FixCollector`] sink; the monitor's tick replaces that sink when decisions are
//! built (issue 6), and this command then also writes the decision log.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context as _;

use crate::link::replay::{FixCollector, ReplaySummary, replay};
use crate::link::telemetry::{TargetSystem, TelemetryDecoder};
use crate::link::tlog::TlogReader;

/// Arguments of `driftguard replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The tlog to replay (8-byte big-endian µs timestamp + raw MAVLink frame per record).
    pub file: PathBuf,
    /// System id of the vehicle to follow (default: the first autopilot heard).
    #[arg(long, value_name = "SYSID")]
    pub target_system: Option<u8>,
    /// Also print every GNSS fix (time, fix type, position, satellites, accuracy).
    #[arg(long)]
    pub fixes: bool,
}

/// Run `driftguard replay`.
///
/// # Errors
/// When the file cannot be opened or read (bad content is counted, never an error).
pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let (summary, fixes) = replay_file(&args)?;
    print!("{}", report(&args, &summary, &fixes));
    Ok(())
}

/// Replay `args.file` and return the counts and fixes.
///
/// # Errors
/// When the file cannot be opened or read.
pub fn replay_file(args: &ReplayArgs) -> anyhow::Result<(ReplaySummary, FixCollector)> {
    let mut reader = TlogReader::open(&args.file)?;
    let target = args
        .target_system
        .map_or(TargetSystem::FirstAutopilot, TargetSystem::Fixed);
    let mut decoder = TelemetryDecoder::new(target);
    let mut fixes = FixCollector::default();
    let summary = replay(&mut reader, &mut decoder, &mut fixes)
        .with_context(|| format!("replaying {}", args.file.display()))?;
    Ok((summary, fixes))
}

fn seconds(us: u64, origin_us: u64) -> f64 {
    us.saturating_sub(origin_us) as f64 * 1e-6
}

/// The human-readable report (deterministic: sorted maps, fixed formats).
#[must_use]
pub fn report(args: &ReplayArgs, s: &ReplaySummary, fixes: &FixCollector) -> String {
    let mut out = String::new();
    let (t0, t1) = s.time_span_us.unwrap_or((0, 0));
    let _ = writeln!(out, "replay {}", args.file.display());
    let _ = writeln!(
        out,
        "records: {} decoded over {:.1} s; target system: {}; record timestamps going backwards: {}",
        s.records,
        seconds(t1, t0),
        s.target_system
            .map_or_else(|| "none heard".to_owned(), |id| id.to_string()),
        s.timestamps_backwards,
    );
    let _ = writeln!(out, "decoded messages by type:");
    for (name, n) in &s.decode.messages {
        let _ = writeln!(out, "  {name:<32} {n:>8}");
    }
    let _ = writeln!(out, "telemetry for the tick:");
    if s.decode.telemetry.is_empty() {
        let _ = writeln!(out, "  none");
    }
    for (kind, n) in &s.decode.telemetry {
        let _ = writeln!(out, "  {kind:<32} {n:>8}");
    }
    let _ = writeln!(
        out,
        "not for the tick: {} ignored (target system), {} from other systems",
        s.decode.ignored, s.decode.other_system
    );
    let _ = writeln!(out, "rejected by validation:");
    if s.decode.rejected.is_empty() {
        let _ = writeln!(out, "  none");
    }
    for (reason, n) in &s.decode.rejected {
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
