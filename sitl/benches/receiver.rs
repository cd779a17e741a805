//! Receiver bench: one simulated GNSS tick = sky (`Constellation::visible`) +
//! pseudoranges (eq 1) + warm-started solve (eq 2–7), for both presets, plus
//! the solve alone and the paper's drift spoofer in the loop.
//! Run: `cargo bench -p driftguard-sitl --bench receiver`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
use criterion::{Criterion, criterion_group, criterion_main};
use driftguard_sitl::geo::{Geodetic, LocalFrame};
use driftguard_sitl::gnss::{
    AttackKind, AttackParams, Constellation, ConstellationConfig, Preset, Receiver, SpoofContext,
    Spoofer, pseudoranges,
};
use driftguard_sitl::rng;
use nalgebra::Vector3;
use std::hint::black_box;

fn tick(c: &mut Criterion, name: &str, preset: Preset, spoof: bool) {
    let frame = LocalFrame::new(Geodetic::from_deg(52.07, -0.63, 110.0));
    let cfg = ConstellationConfig {
        preset,
        sky_time_offset_s: Some(1_000.0),
        ..ConstellationConfig::default()
    };
    let sky = Constellation::new(&cfg, &frame, &mut rng::seeded(1)).unwrap();
    let mut noise = rng::seeded(2);
    let mut rx = Receiver::new(1.0);
    let params = AttackParams {
        onset_step: 0,
        duration_steps: 50,
        ..AttackParams::default()
    };
    let mut spoofer = Spoofer::new(AttackKind::Drift, &params, &frame);
    let (mut sats, mut meas) = (Vec::with_capacity(32), Vec::with_capacity(32));
    let mut step = 0u32;
    c.bench_function(name, |b| {
        b.iter(|| {
            step = step.wrapping_add(1);
            let t_s = 0.2 * f64::from(step % 1_000);
            let enu = Vector3::new(100.0 + t_s, 50.0, 40.0);
            let truth = frame.enu_to_ecef(&enu);
            sky.visible(t_s, &truth, &mut sats);
            pseudoranges(&truth, 3_000.0, &sats, 1.0, &mut noise, &mut meas);
            if spoof {
                let ctx = SpoofContext {
                    step: step % 1_000,
                    t_s,
                    truth_enu_m: enu,
                    clock_bias_m: 3_000.0,
                    sigma_m: 1.0,
                };
                spoofer.apply(&ctx, &mut meas, &mut noise);
            }
            black_box(rx.solve(&meas).unwrap())
        })
    });
}

fn solve_only(c: &mut Criterion) {
    let frame = LocalFrame::new(Geodetic::from_deg(52.07, -0.63, 110.0));
    let cfg = ConstellationConfig {
        sky_time_offset_s: Some(1_000.0),
        ..ConstellationConfig::default()
    };
    let sky = Constellation::new(&cfg, &frame, &mut rng::seeded(1)).unwrap();
    let truth = frame.home_ecef();
    let (mut sats, mut meas) = (Vec::new(), Vec::new());
    sky.visible(0.0, &truth, &mut sats);
    pseudoranges(&truth, 3_000.0, &sats, 1.0, &mut rng::seeded(2), &mut meas);
    let mut rx = Receiver::new(1.0);
    c.bench_function("solve_only_gps_warm", |b| {
        b.iter(|| black_box(rx.solve(black_box(&meas)).unwrap()))
    });
}

fn all(c: &mut Criterion) {
    tick(c, "tick_gps_sky_ranges_solve", Preset::Gps, false);
    tick(
        c,
        "tick_pseudolites_sky_ranges_solve",
        Preset::Pseudolites,
        false,
    );
    tick(c, "tick_gps_with_drift_spoofer", Preset::Gps, true);
    solve_only(c);
}

criterion_group!(benches, all, parts);
criterion_main!(benches);

fn parts(c: &mut Criterion) {
    let frame = LocalFrame::new(Geodetic::from_deg(52.07, -0.63, 110.0));
    let cfg = ConstellationConfig {
        sky_time_offset_s: Some(1_000.0),
        ..ConstellationConfig::default()
    };
    let sky = Constellation::new(&cfg, &frame, &mut rng::seeded(1)).unwrap();
    let truth = frame.home_ecef();
    let (mut sats, mut meas) = (Vec::with_capacity(32), Vec::with_capacity(32));
    let mut t = 0.0;
    c.bench_function("visible_gps", |b| {
        b.iter(|| {
            t += 0.2;
            sky.visible(black_box(t), &truth, &mut sats);
            black_box(sats.len())
        })
    });
    let mut noise = rng::seeded(2);
    c.bench_function("pseudoranges_gps", |b| {
        b.iter(|| {
            pseudoranges(&truth, 3_000.0, &sats, 1.0, &mut noise, &mut meas);
            black_box(meas.len())
        })
    });
}
