//! Issue 13 end to end: the bundled SITL (`driftguard_sitl::autopilot::serve`) and the
//! monitor over loopback UDP on an ephemeral port, in lockstep, through `driftguard
//! rehearse`'s library entry, with the IMU, ATTITUDE and SCALED_PRESSURE streamed over
//! MAVLink at the monitor's request (50 Hz by default). The attack is a 1 m/s
//! const-velocity drag east (the paper's scenario with `[attack] velocity_enu_m_s =
//! [1.0, 0.0, 0.0]`), too gentle for the q-based detectors' thresholds to be the
//! point: the inertial check is. Every episode is bounded by the rehearsal's own
//! lockstep timeout; nothing sleeps.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{TempDir, fixture};

use std::path::{Path, PathBuf};

use driftguard::cli::rehearse::{RehearseArgs, rehearse};
use driftguard::cli::replay::{ReplayArgs, replay_file};

/// The paper's scenario with a 1 m/s drag east, in `dir`.
fn drag_scenario(dir: &Path) -> PathBuf {
    let paper = std::fs::read_to_string(fixture("scenarios/paper.toml")).unwrap();
    let line = paper
        .lines()
        .find(|l| l.trim_start().starts_with("velocity_enu_m_s"))
        .unwrap();
    let text = paper.replace(line, "velocity_enu_m_s = [1.0, 0.0, 0.0]");
    assert_ne!(text, paper);
    let path = dir.join("drag.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Rehearse the attacked episode; its decision log and the monitor's tlog.
fn rehearse_drag(name: &str) -> (String, PathBuf, TempDir) {
    let dir = TempDir::new(name);
    let scenario = drag_scenario(dir.path());
    let results = rehearse(&RehearseArgs {
        attack: "const-velocity".to_owned(),
        response: "alarm".to_owned(),
        scenario: Some(scenario),
        decision_log_dir: Some(dir.path().to_path_buf()),
        attacked_only: true,
        ..RehearseArgs::default()
    })
    .unwrap();
    assert_eq!(results.len(), 1, "{results:?}");
    assert_eq!(results[0].attack, "const-velocity");
    assert_eq!(results[0].lockstep_timeouts, 0, "{:?}", results[0]);
    let mut jsonl = None;
    let mut tlog = None;
    for e in std::fs::read_dir(dir.path()).unwrap() {
        let p = e.unwrap().path();
        match p.extension().and_then(|x| x.to_str()) {
            Some("jsonl") => jsonl = Some(p),
            Some("tlog") => tlog = Some(p),
            _ => {}
        }
    }
    let log = std::fs::read_to_string(jsonl.unwrap()).unwrap();
    (log, tlog.unwrap(), dir)
}

fn ins_events(log: &str) -> Vec<serde_json::Value> {
    log.lines()
        .filter(|l| l.contains(r#""event":"ins_"#))
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn highres_imu_reaches_the_monitor_over_udp() {
    let (log, tlog, _dir) = rehearse_drag("ins-e2e-stream");
    let (_, tap) = replay_file(&ReplayArgs {
        file: tlog,
        ..ReplayArgs::default()
    })
    .unwrap();
    let msgs = &tap.decode_stats().messages;
    let count = |name: &str| msgs.get(name).copied().unwrap_or(0);
    let fixes = count("GPS_RAW_INT");
    eprintln!(
        "monitor's tlog: {} GPS_RAW_INT, {} HIGHRES_IMU, {} ATTITUDE, {} SCALED_PRESSURE, {} SCALED_IMU, {} RAW_IMU",
        fixes,
        count("HIGHRES_IMU"),
        count("ATTITUDE"),
        count("SCALED_PRESSURE"),
        count("SCALED_IMU"),
        count("RAW_IMU")
    );
    assert!(fixes > 100, "{msgs:?}");
    // 50 Hz at a 5 Hz fix rate: 10 samples per fix (the first ticks come before
    // the IMU request is answered).
    for name in ["HIGHRES_IMU", "ATTITUDE", "SCALED_PRESSURE"] {
        assert!(
            count(name) >= 9 * fixes,
            "{name}: {} for {fixes} fixes",
            count(name)
        );
    }
    assert_eq!(
        count("SCALED_IMU") + count("RAW_IMU"),
        0,
        "one IMU source asked for"
    );
    // Availability is said, first at the first tick, and never with a NaN.
    let events = ins_events(&log);
    assert!(!events.is_empty(), "no ins event in\n{log}");
    assert!(
        !log.contains("NaN"),
        "a NaN in the decision log (never on the wire or in the log)"
    );
}

#[test]
fn a_one_metre_per_second_drag_alarms_ins() {
    let (log, _tlog, _dir) = rehearse_drag("ins-e2e-alarm");
    let events = ins_events(&log);
    assert!(
        events.iter().any(|e| e["event"] == "ins_available"),
        "the check never became available: {events:?}"
    );
    let alarmed = log
        .lines()
        .filter(|l| l.starts_with(r#"{"t_us""#))
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .any(|d| {
            d["detectors"].as_array().is_some_and(|ds| {
                ds.iter()
                    .any(|r| r["name"] == "ins" && r["alarm"] == serde_json::Value::Bool(true))
            })
        });
    assert!(alarmed, "ins never alarmed");
}
