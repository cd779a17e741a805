//! Flight logs in: the whole folder `../shared/data/reallogs/` (or `DRIFTGUARD_DATA`)
//! imported (DataFlash / ULog reader), turned into its timeline and ticked through the
//! daemon core and the real brain in watch mode, as `driftguard replay DIR` runs each
//! nominal flight. The `import` baseline is the readers alone, in the same run. The
//! bench prints the folder's flight seconds, so seconds of flight per second of
//! compute (the real-time factor; the bar is ≥ 2,000×) is that over the time
//! criterion reports. Skipped, in one line, when the folder is absent.
//! Run: `cargo bench --bench logs`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use driftguard::daemon::{BrainConfig, CoreConfig, StreamIntervals};
use driftguard::eval::reallogs::run_log;
use driftguard::link::command::CommandConfig;
use driftguard::link::vocab::TargetSystem;
use driftguard::monitor::Mode;

fn folder() -> Option<PathBuf> {
    let root = std::env::var_os("DRIFTGUARD_DATA").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"),
        PathBuf::from,
    );
    let dir = root.join("reallogs");
    dir.is_dir().then_some(dir)
}

fn bench(c: &mut Criterion) {
    let Some(dir) = folder() else {
        eprintln!("bench logs: ../shared/data/reallogs absent (set DRIFTGUARD_DATA), skipped");
        return;
    };
    let paths = driftguard::eval::reallogs::logs_in(&dir).unwrap();
    let bytes: Vec<(String, Vec<u8>)> = paths
        .iter()
        .map(|p| (p.display().to_string(), std::fs::read(p).unwrap()))
        .collect();
    let logs: Vec<_> = bytes
        .iter()
        .map(|(n, b)| (n.clone(), driftguard::logs::read(b).unwrap()))
        .collect();
    let flight_s: f64 = logs
        .iter()
        .map(|(_, l)| {
            let t: Vec<u64> = l.imu.iter().map(|r| r.time_us.as_us()).collect();
            t.last()
                .zip(t.first())
                .map_or(0.0, |(b, a)| (b - a) as f64 * 1e-6)
        })
        .sum();
    eprintln!(
        "bench logs: {} logs, {flight_s:.0} s of flight (IMU span); real-time factor = {flight_s:.0} s / the time per iteration",
        logs.len()
    );
    let brain = BrainConfig {
        mode: Mode::Watch,
        model_dir: None,
        goal_enu_m: None,
        obstacle_radius_m: 5.0,
        detector: Default::default(),
        response: driftguard::monitor::Policy::parse(driftguard::config::DEFAULT_RESPONSE).unwrap(),
        profile: None,
    };
    let core = CoreConfig {
        mode: Mode::Watch,
        target: TargetSystem::Fixed(1),
        heartbeat_timeout_us: 3_000_000,
        streams: StreamIntervals {
            gps_raw_int_us: Some(200_000),
            global_position_int_us: None,
            adsb_vehicle_us: None,
            sim_state_us: None,
            ekf_status_report_us: None,
            imu_us: Some(20_000),
            attitude_us: Some(20_000),
            scaled_pressure_us: Some(20_000),
        },
        commands: CommandConfig::default(),
        response_text: driftguard::config::DEFAULT_RESPONSE.to_owned(),
        passive: true,
        readiness: None,
    };
    let mut g = c.benchmark_group("reallogs");
    g.sample_size(10);
    g.bench_function("import", |b| {
        b.iter(|| {
            for (_, raw) in &bytes {
                black_box(driftguard::logs::read(raw).unwrap());
            }
        });
    });
    g.bench_function("import+tick", |b| {
        b.iter(|| {
            for (name, raw) in &bytes {
                let log = driftguard::logs::read(raw).unwrap();
                black_box(run_log(name, &log, &brain, &core, None).unwrap());
            }
        });
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
