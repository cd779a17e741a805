//! `driftguard replay FILE.tlog` on the three real logs: each replays without error
//! and reports decoded messages, skipped frames and GNSS fixes.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{driftguard, output};

use std::path::PathBuf;

use driftguard::cli::replay::{ReplayArgs, replay_file, report};
use driftguard::link::replay::{Item, Record, RecordSink, replay};
use driftguard::link::telemetry::{Decoded, TelemetryDecoder};
use driftguard::link::tlog::TlogReader;
use driftguard::link::vocab::{TargetSystem, Telemetry};

const LOGS: [&str; 3] = [
    "dronekit-flight-replay.tlog",
    "ardusub-small.tlog",
    "rust-mavlink-log.tlog",
];

/// The shared tlogs (`../shared/data/tlogs`), or `None` after one line saying the test
/// skips.
fn tlogs() -> Option<PathBuf> {
    common::shared_data("tlogs")
}

fn tlog(name: &str) -> PathBuf {
    tlogs().map_or_else(|| PathBuf::from(name), |d| d.join(name))
}

fn args(name: &str) -> ReplayArgs {
    ReplayArgs {
        file: tlog(name),
        target_system: None,
        fixes: false,
        ..ReplayArgs::default()
    }
}

#[test]
fn the_binary_replays_every_real_log() {
    if tlogs().is_none() {
        return;
    }
    for name in LOGS {
        let out = output(driftguard().arg("replay").arg(tlog(name)));
        let stdout = out.stdout;
        assert!(out.ok, "{name}: {}", out.stderr);
        for needle in [
            "decoded messages by type:",
            "GPS_RAW_INT",
            "skipped by the tlog reader:",
            "gps fixes: ",
        ] {
            assert!(stdout.contains(needle), "{name}: missing {needle:?}");
        }
    }
}

#[test]
fn a_missing_file_is_one_clear_error() {
    if tlogs().is_none() {
        return;
    }
    let out = output(driftguard().args(["replay", "no/such/file.tlog"]));
    assert!(!out.ok);
    let stderr = out.stderr;
    assert!(stderr.contains("no/such/file.tlog"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
}

#[test]
fn replay_counts_match_the_logs() {
    if tlogs().is_none() {
        return;
    }
    let (s, fixes) = replay_file(&args("dronekit-flight-replay.tlog")).unwrap();
    assert_eq!(s.records, 75_477);
    assert_eq!(fixes.target_system(), Some(1));
    // Every GPS_RAW_INT decodes: its stamp is the daemon clock's to judge.
    assert_eq!(fixes.decode_stats().telemetry.get("gps_raw"), Some(&2858));
    assert_eq!(fixes.fixes.len(), 2858);
    assert_eq!(fixes.fix_types.get("3d"), Some(&2710));
    // The vehicle's clocks restart once mid-log (a reboot): the time going back is
    // reported once per stream, not fatal: GLOBAL_POSITION_INT, and (issue 13) the
    // inertial RAW_IMU, ATTITUDE and SCALED_PRESSURE.
    assert_eq!(
        fixes.decode_stats().rejected.get("time_went_backwards"),
        Some(&4)
    );
    for (message, kind) in [
        ("RAW_IMU", "raw_imu"),
        ("ATTITUDE", "attitude"),
        ("SCALED_PRESSURE", "scaled_pressure"),
    ] {
        let s = fixes.decode_stats();
        assert_eq!(
            s.messages.get(message).map(|n| n - 1),
            s.telemetry.get(kind).copied(),
            "{message}: one sample rejected at the reboot"
        );
    }
    let (la0, la1, lo0, lo1) = fixes.bounds_3d().unwrap();
    assert!(la0 > -35.37 && la1 < -35.36 && lo0 > 149.16 && lo1 < 149.17);

    let (_, fixes) = replay_file(&args("ardusub-small.tlog")).unwrap();
    assert_eq!(
        fixes.decode_stats().telemetry.get("home_position"),
        Some(&1)
    );
    assert!(fixes.fixes.iter().any(|f| f.fix.fix_type.is_3d()));
    assert!(fixes.decode_stats().rejected.is_empty());

    let (s, fixes) = replay_file(&args("rust-mavlink-log.tlog")).unwrap();
    assert_eq!(s.records, 1426);
    assert_eq!(fixes.fix_types.get("no_gps"), Some(&36));
    let text = report(&args("rust-mavlink-log.tlog"), &s, &fixes);
    assert!(text.contains("gps fixes: 36 (no_gps 36)"), "{text}");
    assert!(!text.contains("t_s"), "no fix table unless asked");
    let listed = report(
        &ReplayArgs {
            fixes: true,
            ..args("rust-mavlink-log.tlog")
        },
        &s,
        &fixes,
    );
    assert_eq!(listed.lines().count(), text.lines().count() + 1 + 36);
}

/// The replay loop calls whatever sink it is given (the report's tap and the
/// daemon's core are two).
#[test]
fn the_sink_is_swappable() {
    if tlogs().is_none() {
        return;
    }
    struct Heartbeats {
        decoder: TelemetryDecoder,
        armed: usize,
        total: usize,
        last_us: u64,
    }
    impl RecordSink for Heartbeats {
        type Error = ();
        fn on_record(&mut self, r: &Record<'_>) -> Result<(), ()> {
            assert!(r.now_us.as_us() >= self.last_us, "log order");
            self.last_us = r.now_us.as_us();
            let Item::Frame(entry) = r.item else {
                unreachable!("a tlog holds frames")
            };
            if let Ok(Decoded::Telemetry(Telemetry::Heartbeat(hb))) =
                self.decoder.decode(&entry.header, &entry.message)
            {
                self.total += 1;
                self.armed += usize::from(hb.armed);
            }
            Ok(())
        }
    }
    let mut reader = TlogReader::open(&tlog("dronekit-flight-replay.tlog")).unwrap();
    let mut sink = Heartbeats {
        decoder: TelemetryDecoder::new(TargetSystem::Fixed(1)),
        armed: 0,
        total: 0,
        last_us: 0,
    };
    replay(&mut reader, &mut sink).unwrap();
    assert_eq!(sink.total, 1047);
    assert!(
        sink.armed > 0 && sink.armed < sink.total,
        "the flight arms and disarms"
    );
}
