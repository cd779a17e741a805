//! Issue 13 on recorded flights: replaying the real tlogs of `../shared/data/tlogs/` (their
//! RAW_IMU streams at about 2 Hz, far too slow for the inertial check) drives the IMU
//! path through the same `Core` as a live link and ends with `ins` unavailable, said
//! once in the decision log, without an error. The assertions read the lines the
//! monitor writes, so they stay meaningful when the real check replaces the stub.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::TempDir;

use driftguard::cli::replay::{ReplayArgs, replay_decisions, replay_file};

#[test]
fn replaying_the_real_logs_reports_ins_unavailable_once_without_error() {
    let Some(tlogs) = common::shared_data("tlogs") else {
        return;
    };
    let dir = TempDir::new("ins-replay");
    for name in ["dronekit-flight-replay.tlog", "ardusub-small.tlog"] {
        let args = ReplayArgs {
            file: tlogs.join(name),
            ..ReplayArgs::default()
        };
        // The recording holds RAW_IMU (and ATTITUDE): the decoder converts it.
        let (_, tap) = replay_file(&args).unwrap();
        let raw = tap
            .decode_stats()
            .telemetry
            .get("raw_imu")
            .copied()
            .unwrap_or(0);
        assert!(raw > 0, "{name}: {:?}", tap.decode_stats().telemetry);

        let path = dir.join(format!("{name}.jsonl"));
        let line = replay_decisions(&args, &path).unwrap();
        assert!(line.contains("ins unavailable"), "{name}: {line}");
        let log = std::fs::read_to_string(&path).unwrap();
        let ins: Vec<&str> = log
            .lines()
            .filter(|l| l.contains(r#""event":"ins_"#))
            .collect();
        assert_eq!(ins.len(), 1, "{name}: one availability event\n{log}");
        assert!(
            ins[0].starts_with(r#"{"event":"ins_unavailable","t_us":"#)
                && ins[0].contains(r#""reason":""#),
            "{name}: {}",
            ins[0]
        );
        assert!(
            !log.contains("NaN") && !log.contains("null,\"reason\""),
            "{name}"
        );
        eprintln!("{name}: {raw} RAW_IMU decoded; {line}");
    }
}
