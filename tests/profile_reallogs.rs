//! The inertial check on real sensors, on the real flights of
//! `../shared/data/reallogs/` (each test skips, in one line, where the folder is
//! absent): the shipped real-vehicle profile at the logs' own IMU rates (10, 25 and
//! 50 Hz) and at rates and losses made from them (decimated to 10 and 25 Hz,
//! interpolated to 400 Hz, jittered, 30 % of the samples lost), GNSS without
//! accuracy fields, take-off and landing, a calibration round trip, and the
//! profile's refusal of a slower IMU than it was fitted on.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use driftguard::daemon::{BrainConfig, CoreConfig};
use driftguard::eval::reallogs::{LogRun, imu_rate_hz, run_log};
use driftguard::logs::ImportedLog;
use driftguard::monitor::VehicleProfile;
use driftguard::time::VehicleUs;

fn configs(profile: Option<VehicleProfile>) -> (BrainConfig, CoreConfig) {
    use driftguard::config::{MonitorConfig, Overrides};
    let overrides = Overrides {
        mode: Some("watch".to_owned()),
        ..Overrides::default()
    };
    let cfg = MonitorConfig::load(None, &overrides).unwrap();
    (
        BrainConfig {
            profile,
            ..driftguard::cli::monitor::brain_config(&cfg)
        },
        driftguard::cli::monitor::core_config(&cfg),
    )
}

fn shipped() -> VehicleProfile {
    VehicleProfile::shipped_real().unwrap()
}

fn open(name: &str) -> Option<ImportedLog> {
    let path = common::shared_data(&format!("reallogs/{name}"))?;
    Some(driftguard::logs::open(&path).unwrap())
}

fn nominal(name: &str, log: &ImportedLog, profile: Option<VehicleProfile>) -> LogRun {
    let (b, c) = configs(profile);
    run_log(name, log, &b, &c, None).unwrap()
}

/// A deterministic generator for the resampling (xorshift64*).
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Keep every `k`-th IMU sample.
fn decimate(log: &ImportedLog, k: usize) -> ImportedLog {
    let mut out = log.clone();
    out.imu = log.imu.iter().step_by(k).copied().collect();
    out
}

/// `n` samples per recorded interval, linearly interpolated (a faster IMU).
fn interpolate(log: &ImportedLog, n: u64) -> ImportedLog {
    let mut out = log.clone();
    out.imu.clear();
    for w in log.imu.windows(2) {
        let (a, b) = (w[0], w[1]);
        for j in 0..n {
            let f = j as f64 / n as f64;
            let mut s = a;
            s.time_us = a
                .time_us
                .saturating_add(b.time_us.saturating_sub(a.time_us) * j / n);
            for i in 0..3 {
                s.specific_force_frd_m_s2[i] =
                    a.specific_force_frd_m_s2[i] * (1.0 - f) + b.specific_force_frd_m_s2[i] * f;
            }
            out.imu.push(s);
        }
    }
    out
}

/// Every stamp moved by up to ±`frac` of the interval (order kept), and a fraction
/// `loss` of the samples lost.
fn jitter_and_lose(log: &ImportedLog, frac: f64, loss: f64, seed: u64) -> ImportedLog {
    let mut rng = Rng(seed);
    let mut out = log.clone();
    let dt = (1e6 / imu_rate_hz(log)) as i64;
    let mut last = 0u64;
    out.imu = log
        .imu
        .iter()
        .filter_map(|s| {
            let keep = rng.next_f64() >= loss;
            let shift = ((rng.next_f64() * 2.0 - 1.0) * frac * dt as f64) as i64;
            let t = (s.time_us.as_us() as i64 + shift).max(last as i64 + 1) as u64;
            keep.then(|| {
                last = t;
                let mut s = *s;
                s.time_us = VehicleUs::from_us(t);
                s
            })
        })
        .collect();
    out
}

fn median_statistic(r: &LogRun) -> f64 {
    let mut s: Vec<f64> = r.trace.iter().filter_map(|p| p.statistic).collect();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

fn traced(name: &str, log: &ImportedLog) -> LogRun {
    let (b, c) = configs(Some(shipped()));
    driftguard::eval::reallogs::run_log_traced(name, log, &b, &c, None).unwrap()
}

#[test]
fn the_check_runs_at_the_logs_own_10_25_and_50_hz_without_false_alarms() {
    for name in [
        "erle_pxf_plane_4-12-2014_329.BIN",
        "DeLorean_00000001.BIN",
        "erle_pxf_copter_5-12-2014_218.BIN",
    ] {
        let Some(log) = open(name) else { return };
        let run = nominal(name, &log, Some(shipped()));
        eprintln!(
            "{name}: IMU {:.0} Hz, ins available on {:.0} % of {} ticks",
            imu_rate_hz(&log),
            100.0 * run.availability(),
            run.ticks
        );
        assert!(run.availability() >= 0.9, "{name}: {run:?}");
        assert_eq!(run.alarm_s, None, "{name}");
        // The simulator's table stands down on 10 and 25 Hz: the profile is what
        // makes the check run.
        if imu_rate_hz(&log) < 40.0 {
            let sitl = nominal(name, &log, None);
            assert!(sitl.availability() < 0.1, "{name}: {sitl:?}");
        }
    }
}

#[test]
fn decimated_interpolated_jittered_and_lossy_imu_streams_keep_the_check() {
    let name = "erle_pxf_copter_5-12-2014_218.BIN";
    let Some(log) = open(name) else { return };
    let base = traced(name, &log);
    let m0 = median_statistic(&base);
    let cases = [
        ("10 Hz", decimate(&log, 5)),
        ("25 Hz", decimate(&log, 2)),
        ("400 Hz", interpolate(&log, 8)),
        ("jitter ±30 %", jitter_and_lose(&log, 0.3, 0.0, 7)),
        ("30 % lost", jitter_and_lose(&log, 0.0, 0.3, 11)),
        (
            "25 Hz, 30 % lost",
            jitter_and_lose(&decimate(&log, 2), 0.2, 0.3, 13),
        ),
    ];
    for (what, l) in cases {
        let r = traced(name, &l);
        let m = median_statistic(&r);
        eprintln!(
            "{what}: IMU {:.0} Hz, available {:.0} %, median statistic {m:.3} (as recorded {m0:.3}), alarm {:?}",
            imu_rate_hz(&l),
            100.0 * r.availability(),
            r.alarm_s
        );
        assert!(r.availability() >= 0.9, "{what}: {:.2}", r.availability());
        assert_eq!(r.alarm_s, None, "{what}");
        assert!(m < 3.0 * m0 + 0.5, "{what}: median {m} against {m0}");
    }
}

#[test]
fn gnss_without_accuracy_fields_take_off_and_landing_raise_no_alarm() {
    // The 2014 erle logs' GPS records carry HDop, not the receiver's accuracies:
    // every fix arrives with h_acc unknown. Each flight takes off and lands.
    let name = "erle_pxf_copter_14-11-2014_118.BIN";
    let Some(log) = open(name) else { return };
    let fixes: Vec<_> = log.gnss.iter().filter(|f| f.fix_type.is_3d()).collect();
    assert!(!fixes.is_empty());
    assert!(
        fixes.iter().all(|f| f.h_acc_m.is_none()),
        "accuracy fields present"
    );
    assert!(log.armed.len() >= 2, "an arming and a disarming");
    let run = nominal(name, &log, Some(shipped()));
    assert!(run.availability() >= 0.9, "{run:?}");
    assert_eq!(run.alarm_s, None);
}

#[test]
fn a_profile_refuses_an_imu_slower_than_it_was_fitted_on() {
    let name = "DeLorean_00000001.BIN";
    let Some(log) = open(name) else { return };
    let mut p = shipped();
    p.imu.calibrated_min_rate_hz = 50.0;
    let (b, c) = configs(Some(p));
    let e = run_log(name, &log, &b, &c, None).expect_err("25 Hz under a 50 Hz profile");
    let msg = e.to_string();
    assert!(msg.contains("25 Hz") && msg.contains("50 Hz"), "{msg}");
    assert!(!msg.contains('\n'));
}

#[test]
fn a_profile_fitted_on_some_flights_loads_and_its_held_out_flights_pass() {
    let Some(dir) = common::shared_data("reallogs") else {
        return;
    };
    let work = std::env::temp_dir().join(format!("driftguard-profile-{}", std::process::id()));
    let logs = work.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    for f in [
        "erle_pxf_copter_15-12-2014_16.BIN",
        "erle_pxf_copter_8-10-2014_11.BIN",
        "erle_pxf_copter_09-10-2014_25.BIN",
    ] {
        std::fs::copy(dir.join(f), logs.join(f)).unwrap();
    }
    let out_path = work.join("erle.json");
    let out = common::driftguard()
        .args(["calibrate", "--logs"])
        .arg(&logs)
        .args(["--grid", "small", "--name", "erle-trial", "--out"])
        .arg(&out_path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("flight hours") && stdout.contains("per flight hour"),
        "{stdout}"
    );
    let p = VehicleProfile::load(&out_path).unwrap();
    let cal = p.calibration.clone().unwrap();
    assert_eq!(p.name, "erle-trial");
    assert_eq!(cal.fit_logs.len() + cal.held_out_logs.len(), 3);
    assert_eq!(cal.held_out_logs.len(), 1, "every third log held out");
    assert!(cal.flight_hours > 0.05, "{cal:?}");
    assert!(
        cal.command.starts_with("driftguard calibrate --logs "),
        "{}",
        cal.command
    );
    // The profile loads where the monitor's `replay` takes it, and the held-out
    // flight runs clean under it.
    let held = &cal.held_out_logs[0];
    let replay = common::driftguard()
        .arg("replay")
        .arg(logs.join(held))
        .arg("--profile")
        .arg(&out_path)
        .args(["--attack", "jump"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&replay.stdout);
    assert!(
        replay.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    let log = driftguard::logs::open(&logs.join(held)).unwrap();
    assert_eq!(nominal(held, &log, Some(p)).alarm_s, None, "{held}");
}
