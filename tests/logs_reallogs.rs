//! Flight logs end to end on the real logs of `../shared/data/reallogs/` (skipped,
//! in one line, where the folder is absent): the batch report's JSON schema, a log
//! imported directly against its exported tlog (the same decision log, byte for
//! byte), and an injected drag seen in the log's fixes.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use driftguard::time::VehicleUs;
use std::path::Path;

use driftguard::logs::attack::{LogAttack, inject};
use driftguard_sitl::gnss::spoofer::{AttackKind, AttackParams};

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("driftguard-logs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn the_batch_over_a_folder_writes_its_json_schema() {
    let Some(dir) = common::shared_data("reallogs") else {
        return;
    };
    // Two logs: a copy of the folder's smallest copter flight and its PX4 SITL log.
    let work = tmp("batch");
    std::fs::create_dir_all(&work).unwrap();
    for f in ["erle_pxf_copter_8-10-2014_11.BIN", "sample_px4_events.ulg"] {
        std::fs::copy(dir.join(f), work.join(f)).unwrap();
    }
    let json = tmp("batch.json");
    let out = common::driftguard()
        .args(["replay", work.to_str().unwrap(), "--onset", "10", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("false alarms"), "{stdout}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["window_s"], 15.0);
    let runs = v["runs"].as_array().unwrap();
    // Two logs, nominal + four attacks each (the PX4 log is 22 s: onset 10 s fits).
    assert_eq!(runs.len(), 10, "{v}");
    for r in runs {
        for key in [
            "log",
            "attack",
            "fix_span_s",
            "ticks",
            "ticks_ins_available",
            "onset_s",
            "alarm_s",
            "delay_s",
            "offset_at_alarm_m",
        ] {
            assert!(r.get(key).is_some(), "{key} missing in {r}");
        }
        assert!(r["ticks"].as_u64().unwrap() > 0);
        assert!(r["ticks_ins_available"].as_u64() <= r["ticks"].as_u64());
    }
    let summary = v["summary"].as_array().unwrap();
    let labels: Vec<&str> = summary
        .iter()
        .map(|s| s["attack"].as_str().unwrap())
        .collect();
    assert_eq!(
        labels,
        [
            "none",
            "const-velocity 1 m/s",
            "const-velocity 2 m/s",
            "const-velocity 5 m/s",
            "jump 50 m"
        ]
    );
    for s in summary {
        assert_eq!(s["logs"], 2);
        let a = s["availability"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&a));
    }
    assert_eq!(v["skipped"].as_array().unwrap().len(), 0);
}

fn decision_log(args: &[&str], out: &Path) -> String {
    let o = common::driftguard()
        .args(args)
        .args(["--decision-log-level", "tick", "--decision-log"])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::read_to_string(out).unwrap()
}

#[test]
fn a_log_and_its_exported_tlog_give_the_same_decision_log() {
    let Some(dir) = common::shared_data("reallogs") else {
        return;
    };
    for f in ["log_0036_mechanical_failure.bin", "sample_px4_events.ulg"] {
        let log = dir.join(f);
        let tlog = tmp(&format!("{f}.tlog"));
        let direct = decision_log(
            &[
                "replay",
                log.to_str().unwrap(),
                "--export-tlog",
                tlog.to_str().unwrap(),
            ],
            &tmp(&format!("{f}.direct.jsonl")),
        );
        let replayed = decision_log(
            &["replay", tlog.to_str().unwrap(), "--mode", "watch"],
            &tmp(&format!("{f}.tlog.jsonl")),
        );
        assert!(
            direct.lines().count() > 100,
            "{f}: {} lines",
            direct.lines().count()
        );
        assert_eq!(direct, replayed, "{f}");
    }
}

#[test]
fn a_drag_written_into_a_real_log_moves_its_fixes_from_the_onset() {
    let Some(dir) = common::shared_data("reallogs/erle_pxf_copter_10-11-2014_104.BIN") else {
        return;
    };
    let before = driftguard::logs::open(&dir).unwrap();
    let mut after = before.clone();
    let done = inject(
        &mut after,
        &LogAttack {
            kind: AttackKind::ConstVelocity,
            onset_after_first_fix_s: 45.0,
            params: AttackParams {
                velocity_enu_m_s: [2.0, 0.0, 0.0],
                ..AttackParams::default()
            },
        },
    )
    .unwrap();
    assert!(done.fixes_changed > 100);
    for (a, b) in before.gnss.iter().zip(&after.gnss) {
        let (n, e) =
            driftguard::link::vocab::north_east_m(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg);
        if a.time_us < VehicleUs::from_us(done.onset_us) || !a.fix_type.is_3d() {
            assert!(
                n.abs() + e.abs() < 1e-6,
                "moved before the onset at {}",
                a.time_us
            );
        } else {
            let want = 2.0 * (a.time_us.as_us() - done.onset_us) as f64 * 1e-6;
            // The spoofer counts from its first active fix (within one 0.2 s tick).
            // north_east_m is a local approximation: a few mm per 100 m.
            assert!(
                (e - want).abs() < 0.5 && n.abs() < 1e-3 * (1.0 + e.abs()),
                "t {}: e {e} n {n} want {want}",
                a.time_us
            );
        }
    }
    // The IMU, the attitude and the baro are never touched.
    assert_eq!(before.imu, after.imu);
    assert_eq!(before.attitude, after.attitude);
    assert_eq!(before.baro, after.baro);
}
