//! World::step throughput, receiver solve included: one tick of the default
//! scene (flow command from the perceived position, kinematics, clock,
//! inertial, satellites, eq 1 pseudoranges, Gauss–Newton solve, range rates and
//! the velocity solve, ADS-B track).
//! Target ≥ 200,000 steps/s on one core. Run: `cargo bench --bench world_step`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use driftguard_sitl::flow::FlowParams;
use driftguard_sitl::gnss::AttackKind;
use driftguard_sitl::scenario::Scenario;
use driftguard_sitl::world::{Command, World};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let scenario = Scenario::paper().unwrap();
    let cmd = Command::Flow(FlowParams::nominal());
    let mut group = c.benchmark_group("world");
    group.throughput(Throughput::Elements(1));
    // Steady flight: a fresh world every 250 steps (before the goal), so
    // every measured step is a real flying tick.
    let mut world = World::new(&scenario, None, 1).unwrap();
    let mut seed = 1;
    group.bench_function("step_nominal", |b| {
        b.iter(|| {
            if world.observation().step >= 250 {
                seed += 1;
                world = World::new(&scenario, None, seed).unwrap();
            }
            black_box(world.step(black_box(&cmd)).gnss.pos_enu_m)
        })
    });
    // Under the paper's drift (the spoofer regenerates every pseudorange):
    // restart from a clone of a world already at the onset (step 100).
    let mut onset = World::new(&scenario, Some(AttackKind::Drift), 1).unwrap();
    for _ in 0..100 {
        onset.step(&cmd);
    }
    let mut world = onset.clone();
    group.bench_function("step_drift_attack", |b| {
        b.iter(|| {
            if world.observation().step >= 250 || world.outcome().is_some() {
                world = onset.clone();
            }
            black_box(world.step(black_box(&cmd)).gnss.pos_enu_m)
        })
    });
    // The same without the receiver's Doppler (`gnss.doppler_sigma_m_s = 0`): the
    // baseline for what the range rates and the velocity solve cost.
    let mut plain = scenario.clone();
    plain.gnss.doppler_sigma_m_s = 0.0;
    let mut onset = World::new(&plain, Some(AttackKind::Drift), 1).unwrap();
    for _ in 0..100 {
        onset.step(&cmd);
    }
    let mut world = onset.clone();
    group.bench_function("step_drift_attack_no_doppler", |b| {
        b.iter(|| {
            if world.observation().step >= 250 || world.outcome().is_some() {
                world = onset.clone();
            }
            black_box(world.step(black_box(&cmd)).gnss.pos_enu_m)
        })
    });
    group.bench_function("new_world", |b| {
        b.iter(|| black_box(World::new(&scenario, None, black_box(7)).unwrap()))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
