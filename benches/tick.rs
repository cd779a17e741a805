#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
//! One tick of the monitor (telemetry conversion + Φ + actor + flow field +
//! critic + the standard detectors + latch), over the inputs of a recorded
//! in-process flight. Criterion's estimate, plus p50/p99 of single ticks
//! from a manual loop (printed), since the target is a p99 (≤ 20 µs).
//!
//! `tick/nominal+imu`: the same nominal flight with the inertial check on — the
//! flight's IMU samples (10 per tick, each with its baro sample) pushed before each
//! tick, the model's detector set (with `ins` and `bocpd_dq|ins` when its table has
//! them) and the check's calibrated R; the printed ratio is its p50 and mean over
//! `tick/nominal`'s, same run.

use criterion::{Criterion, criterion_group, criterion_main};
use driftguard::agent::Model;
use driftguard::eval::observe::{
    ObservedTelemetry, baro_from_world, imu_from_world, telemetry_from_observation,
};
use driftguard::monitor::{
    InputConverter, Mode, Monitor, Policy, TickConfig, ins_config, standard_detectors,
};
use driftguard::nav::{BaroSample, ImuSample};
use driftguard::time::VehicleUs;
use driftguard_sitl::gnss::AttackKind;
use driftguard_sitl::scenario::Scenario;
use driftguard_sitl::world::{Command, World};
use nalgebra::Vector3;
use std::hint::black_box;
use std::time::Instant;

/// One tick's recorded inputs: the telemetry and the inertial samples before it.
struct Recorded {
    tel: ObservedTelemetry,
    imu: Vec<ImuSample>,
    baro: Vec<BaroSample>,
}

fn record(attack: Option<AttackKind>) -> (Vec<Recorded>, InputConverter) {
    let scenario = Scenario::paper().unwrap();
    let mut world = World::new(&scenario, attack, 1_000_000_001).unwrap();
    let model = Model::shipped().unwrap();
    let cal = model.meta.calibration.unwrap();
    let mut cfg = TickConfig::from_scenario(&scenario, model.meta.state_scale, Mode::Fly);
    cfg.ins = ins_config(model.meta.detectors.as_ref());
    let mut m = Monitor::new(
        cfg,
        model.policy(),
        standard_detectors(cal, model.meta.detectors.as_ref()).unwrap(),
        Policy::alarm_only(),
    )
    .unwrap();
    let conv = InputConverter::new(world.frame().home, scenario.obstacle.radius_m);
    let mut out = Vec::new();
    while world.outcome().is_none() {
        // Every sample's IMU and pressure, as the daemon takes them at its default
        // rates (`driftguard::eval::observe::push_world_samples`).
        let imu = world.imu_samples().iter().map(imu_from_world).collect();
        let baro = world.imu_samples().iter().map(baro_from_world).collect();
        let tel = telemetry_from_observation(world.observation(), world.frame());
        let inp = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
        let v = m
            .tick(VehicleUs::from_us(tel.time_us), &inp)
            .setpoint_enu_m_s
            .map_or(Vector3::zeros(), Vector3::from);
        out.push(Recorded { tel, imu, baro });
        world.step(&Command::Velocity(v));
    }
    (out, conv)
}

fn fresh_monitor() -> Monitor {
    let scenario = Scenario::paper().unwrap();
    let model = Model::shipped().unwrap();
    let cal = model.meta.calibration.unwrap();
    let mut cfg = TickConfig::from_scenario(&scenario, model.meta.state_scale, Mode::Fly);
    cfg.ins = ins_config(model.meta.detectors.as_ref());
    Monitor::new(
        cfg,
        model.policy(),
        standard_detectors(cal, model.meta.detectors.as_ref()).unwrap(),
        Policy::alarm_only(),
    )
    .unwrap()
}

fn percentiles(mut ns: Vec<u64>) -> (u64, u64, u64) {
    ns.sort_unstable();
    let at = |p: f64| ns[((ns.len() as f64 - 1.0) * p).round() as usize];
    (at(0.5), at(0.99), at(1.0))
}

fn push(m: &mut Monitor, r: &Recorded) {
    for s in &r.imu {
        m.push_imu(*s);
    }
    for s in &r.baro {
        m.push_baro(*s);
    }
}

fn bench_tick(c: &mut Criterion) {
    let mut baseline: Option<(u64, f64)> = None;
    for (name, attack, with_imu) in [
        ("nominal", None, false),
        ("drift", Some(AttackKind::Drift), false),
        ("nominal+imu", None, true),
    ] {
        let (recs, conv) = record(attack);
        // Manual loop: each tick timed alone (the samples pushed inside the timing),
        // 20 flights replayed.
        let mut ns = Vec::new();
        for _ in 0..20 {
            let mut m = fresh_monitor();
            for r in &recs {
                let t0 = Instant::now();
                if with_imu {
                    push(&mut m, r);
                }
                let tel = &r.tel;
                let inp = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
                black_box(m.tick(VehicleUs::from_us(tel.time_us), &inp));
                ns.push(t0.elapsed().as_nanos() as u64);
            }
        }
        let mean = ns.iter().sum::<u64>() as f64 / ns.len().max(1) as f64;
        let (p50, p99, max) = percentiles(ns);
        let imu_per_tick =
            recs.iter().map(|r| r.imu.len()).sum::<usize>() as f64 / recs.len().max(1) as f64;
        println!(
            "tick/{name}: {} ticks per flight, {} IMU samples per tick, p50 {:.2} µs, mean {:.2} µs, p99 {:.2} µs, max {:.2} µs",
            recs.len(),
            if with_imu { imu_per_tick } else { 0.0 },
            p50 as f64 / 1e3,
            mean / 1e3,
            p99 as f64 / 1e3,
            max as f64 / 1e3
        );
        match baseline {
            None => baseline = Some((p50, mean)),
            Some((b50, bmean)) if with_imu => println!(
                "tick/{name} over tick/nominal: p50 x{:.2}, mean x{:.2}",
                p50 as f64 / b50.max(1) as f64,
                mean / bmean.max(1.0)
            ),
            Some(_) => {}
        }
        c.bench_function(&format!("tick/{name}"), |b| {
            let mut m = fresh_monitor();
            let mut i = 0usize;
            b.iter(|| {
                if i == recs.len() {
                    m.reset();
                    i = 0;
                }
                let r = &recs[i];
                i += 1;
                if with_imu {
                    push(&mut m, r);
                }
                let tel = &r.tel;
                let inp = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
                black_box(m.tick(VehicleUs::from_us(tel.time_us), &inp).q)
            });
        });
    }
}

criterion_group!(benches, bench_tick);
criterion_main!(benches);
