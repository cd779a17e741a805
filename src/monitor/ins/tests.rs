//! The check's tests: synthetic flights at constant velocity through
//! [`InsCheck::tick`], and the velocity window.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
use super::*;
use crate::nav::BaroSample;
use crate::nav::ImuSample;

const G: f64 = 9.80665;

/// A level, hovering IMU sample (specific force −g along body z) at `t_us`
/// with heading `yaw_rad`.
fn hover_sample(t_us: u64, yaw_rad: f64) -> ImuSample {
    ImuSample {
        t_us,
        specific_force_frd_m_s2: Vector3::new(0.0, 0.0, -G),
        roll_rad: 0.0,
        pitch_rad: 0.0,
        yaw_rad,
    }
}

/// The design a table without one means (two 12 s shadows, the oldest compared).
fn legacy() -> InsConfig {
    InsConfig::default().with_shadows(&InsShadowDesign::LEGACY)
}

/// A drag along east: its speed and its onset.
#[derive(Debug, Clone, Copy)]
struct Drag {
    /// m/s.
    m_s: f64,
    /// s; the fixes after it carry the drag.
    onset_s: f64,
}

/// A level flight at constant velocity (1.5, 1, 0) m/s through the check: fixes at
/// 5 Hz with a deterministic ±0.5 m noise, each with a baro sample (ISA, home
/// 1013.25 hPa), the IMU at `imu_hz`.
#[derive(Debug, Clone, Copy)]
struct Flight {
    cfg: InsConfig,
    /// Length, s.
    secs: f64,
    /// IMU rate, Hz; 0: no IMU at all.
    imu_hz: u32,
    /// The spoofer's drag; None: a nominal flight.
    drag: Option<Drag>,
    /// The IMU stops after this time, s; None: it runs to the end.
    imu_until_s: Option<f64>,
    /// Each fix also carries the receiver's velocity (consistent with the drag,
    /// as the simulator's spoofer makes it, with a deterministic ±0.05 m/s noise).
    doppler: bool,
}

impl Default for Flight {
    /// A nominal minute at 50 Hz, without the receiver's velocity, the default check.
    fn default() -> Self {
        Self {
            cfg: InsConfig::default(),
            secs: 60.0,
            imu_hz: 50,
            drag: None,
            imu_until_s: None,
            doppler: false,
        }
    }
}

/// What a flight gave: the statistic and the status after each tick, and the check.
struct Flown {
    stats: Vec<Option<f64>>,
    status: Vec<InsStatus>,
    check: InsCheck,
}

impl Flight {
    fn fly(&self) -> Flown {
        let mut chk = InsCheck::new(self.cfg, NavConfig::default()).unwrap();
        let mut buf = SampleBuffer::default();
        let v = Vector3::new(1.5, 1.0, 0.0);
        let mut seed: u64 = 12345;
        let mut noise = || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1.0
        };
        let ticks = (self.secs * 5.0) as u64;
        let (mut stats, mut status) = (Vec::new(), Vec::new());
        let per_tick = (self.imu_hz / 5).max(1);
        for k in 1..=ticks {
            let t_us = k * 200_000;
            let t_s = t_us as f64 * 1e-6;
            let imu_on = self.imu_hz > 0 && self.imu_until_s.is_none_or(|u| t_s <= u);
            if imu_on && self.imu_hz >= 5 {
                for i in 1..=per_tick {
                    let ts = t_us - 200_000 + u64::from(i) * 200_000 / u64::from(per_tick);
                    buf.push_imu(hover_sample(ts, 0.0));
                }
            } else if imu_on && k % u64::from(5 / self.imu_hz) == 0 {
                buf.push_imu(hover_sample(t_us, 0.0));
            }
            buf.push_baro(BaroSample {
                t_us,
                pressure_hpa: 1013.25,
            });
            let mut p = v * t_s + Vector3::new(noise(), noise(), noise());
            let mut vel = GroundVelocity {
                en_m_s: [v.x + 0.1 * noise(), v.y + 0.1 * noise()],
                sigma_m_s: Some(0.1),
            };
            if let Some(d) = self.drag
                && t_s > d.onset_s
            {
                p.x += d.m_s * (t_s - d.onset_s);
                vel.en_m_s[0] += d.m_s;
            }
            let s = chk.tick(t_us, Some(&p), self.doppler.then_some(&vel), true, &mut buf);
            assert!(s.is_none_or(f64::is_finite));
            stats.push(s);
            status.push(chk.status());
        }
        Flown {
            stats,
            status,
            check: chk,
        }
    }
}

/// 1 m/s along east from 30 s.
const DRAG_1_AT_30: Drag = Drag {
    m_s: 1.0,
    onset_s: 30.0,
};

#[test]
fn with_the_doppler_a_drag_steps_the_statistic_at_its_onset() {
    let cfg = InsConfig::default();
    assert!(
        cfg.gnss_velocity,
        "the default design reads the fix's velocity"
    );
    let nom = Flight {
        cfg,
        doppler: true,
        ..Flight::default()
    }
    .fly()
    .stats;
    let nominal_max = nom[70..].iter().flatten().fold(0.0f64, |a, &b| a.max(b));
    assert!(nominal_max < 4.0, "nominal max {nominal_max}");
    // 0.5 m/s from 30 s (tick 150): the first spoofed fix already shows it, where
    // the position part needs the drag to build up.
    let dragged = Flight {
        cfg,
        secs: 30.4,
        drag: Some(Drag {
            m_s: 0.5,
            onset_s: 30.0,
        }),
        doppler: true,
        ..Flight::default()
    };
    let drag = dragged.fly();
    let at_onset = drag.stats[151].unwrap();
    assert!(
        at_onset > 2.0 * nominal_max,
        "at the onset {at_onset}, nominal max {nominal_max}"
    );
    let pos_only = Flight {
        doppler: false,
        ..dragged
    }
    .fly()
    .stats;
    assert!(
        pos_only[151].unwrap() < nominal_max.max(2.0),
        "{:?}",
        pos_only[151]
    );
    // A velocity-part alarm is dated by the caller's run length, not the hinge.
    assert_eq!(drag.check.onset_estimate_us(), None);
    // Without the design's flag the velocity is ignored.
    let ignored = Flight {
        cfg: InsConfig {
            gnss_velocity: false,
            ..cfg
        },
        ..dragged
    }
    .fly()
    .stats;
    assert_eq!(ignored, pos_only);
}

fn mean(xs: &[Option<f64>]) -> f64 {
    let v: Vec<f64> = xs.iter().flatten().copied().collect();
    assert!(!v.is_empty());
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn nominal_flight_gives_a_stationary_statistic() {
    let Flown {
        stats: s,
        status: st,
        ..
    } = Flight {
        secs: 120.0,
        ..Flight::default()
    }
    .fly();
    // Available from 12 s (tick 60) on.
    assert!(!st[50].is_available());
    assert!(st[70].is_available(), "{:?}", st[70]);
    let first = mean(&s[70..340]);
    let second = mean(&s[340..]);
    assert!(first < 2.0 && second < 2.0, "{first} {second}");
    assert!((first - second).abs() < 0.5, "{first} {second}");
}

#[test]
fn a_one_metre_per_second_drag_moves_it() {
    let nom = Flight::default().fly().stats;
    let drag = Flight {
        drag: Some(DRAG_1_AT_30),
        ..Flight::default()
    }
    .fly()
    .stats;
    let n = mean(&nom[200..300]);
    let d = mean(&drag[200..300]);
    assert!(d > 3.0 * n, "nominal {n}, dragged {d}");
}

#[test]
fn longer_lived_shadows_keep_the_evidence_of_an_onset() {
    // A 1 m/s drag from 30 s: with 12 s shadows the compared shadow 10–20 s
    // after the onset started after it; with four 32 s shadows one started
    // before it (a larger normalised residual), and nominal stays near 1.
    let Flown {
        stats: nom,
        status: st,
        ..
    } = Flight {
        secs: 120.0,
        ..Flight::default()
    }
    .fly();
    assert!(!st[50].is_available());
    assert!(st[70].is_available(), "{:?}", st[70]);
    let n = mean(&nom[70..]);
    assert!(n < 2.0, "{n}");
    let dragged = Flight {
        drag: Some(DRAG_1_AT_30),
        ..Flight::default()
    };
    let short = Flight {
        cfg: legacy(),
        ..dragged
    }
    .fly()
    .stats;
    let long = dragged.fly().stats;
    let (s, l) = (mean(&short[200..250]), mean(&long[200..250]));
    assert!(
        l > 1.5 * s && l > 3.0 * n,
        "short {s}, long {l}, nominal {n}"
    );
}

#[test]
fn the_onset_estimate_dates_a_drag_where_it_began() {
    // A 1 m/s drag along east from 30 s, the check run to 40 s: the hinge
    // fitted to the compared shadow's residual puts the onset within a
    // second of 30 s (a BOCPD run length dates the statistic's later shift).
    let mut chk = InsCheck::new(InsConfig::default(), NavConfig::default()).unwrap();
    let mut buf = SampleBuffer::default();
    let v = Vector3::new(1.5, 1.0, 0.0);
    for k in 1..=200u64 {
        let t_us = k * 200_000;
        for i in 1..=10u64 {
            buf.push_imu(hover_sample(t_us - 200_000 + i * 20_000, 0.0));
        }
        let t_s = t_us as f64 * 1e-6;
        // Deterministic ±0.3 m wobble instead of noise.
        let wobble = 0.3 * ((k as f64) * 1.7).sin();
        let mut p = v * t_s + Vector3::new(wobble, -wobble, 0.0);
        if t_s > 30.0 {
            p.x += t_s - 30.0;
        }
        chk.tick(t_us, Some(&p), None, true, &mut buf);
    }
    let t0 = chk.onset_estimate_us().unwrap() as f64 * 1e-6;
    assert!((t0 - 30.0).abs() <= 1.0, "onset estimate {t0} s");
}

#[test]
fn without_imu_the_check_is_unavailable_and_nothing_is_nan() {
    let Flown {
        stats: s,
        status: st,
        ..
    } = Flight {
        secs: 20.0,
        imu_hz: 0,
        ..Flight::default()
    }
    .fly();
    assert!(s.iter().all(Option::is_none));
    assert_eq!(st[99], InsStatus::Unavailable("no IMU yet"));
}

#[test]
fn a_stale_imu_makes_it_unavailable() {
    let Flown {
        stats: s,
        status: st,
        ..
    } = Flight {
        secs: 40.0,
        imu_until_s: Some(30.0),
        ..Flight::default()
    }
    .fly();
    assert!(st[140].is_available());
    assert_eq!(st[160], InsStatus::Unavailable("IMU stale (> 0.5 s)"));
    assert!(s[160..].iter().all(Option::is_none));
}

/// The velocity part's residual: the mean of the last M fixes' (GNSS −
/// shadow), with the GNSS variance of that mean Σσ²/M²; with M = 1 the fix
/// alone, bit for bit (what tables without a window were calibrated on).
#[test]
fn the_velocity_residual_is_the_mean_of_the_last_m_fixes() {
    let mut w = VelocityWindow::EMPTY;
    assert!(w.mean().is_none());
    for k in 0..7 {
        let x = f64::from(k);
        w.push([x, -x], 0.1 * (x + 1.0), 5);
    }
    let (mean, s2) = w.mean().unwrap();
    // The last five: k = 2..=6.
    assert!((mean[0] - 4.0).abs() < 1e-12 && (mean[1] + 4.0).abs() < 1e-12);
    let want: f64 = (2..=6)
        .map(|k| (0.1 * f64::from(k + 1)).powi(2))
        .sum::<f64>()
        / 25.0;
    assert!((s2 - want).abs() < 1e-15, "{s2} {want}");
    let mut one = VelocityWindow::EMPTY;
    one.push([0.3, -0.7], 0.2, 1);
    one.push([0.5, 0.25], 0.1, 1);
    let (mean, s2) = one.mean().unwrap();
    assert_eq!(mean, [0.5, 0.25]);
    assert_eq!(s2.to_bits(), (0.1f64 * 0.1).to_bits());
}

/// A table whose design has no velocity window and no velocity age loads as the
/// fix alone compared from A, and writes neither back.
#[test]
fn a_design_without_the_velocity_fields_loads_as_before() {
    let old = r#"{"window_s": 32.0, "count": 4, "min_age_s": 6.0, "compare": "largest",
        "attitude_tilt_sigma_deg": 0.1, "attitude_yaw_sigma_deg": 1.0, "gnss_velocity": true}"#;
    let d: InsShadowDesign = serde_json::from_str(old).unwrap();
    assert_eq!((d.velocity_window, d.velocity_min_age_s), (1, None));
    let cfg = InsConfig::default().with_shadows(&d);
    assert_eq!(cfg.velocity_window, 1);
    assert_eq!(cfg.velocity_min_age_us, cfg.min_age_us);
    let back = serde_json::to_string(&d).unwrap();
    assert!(!back.contains("velocity_window") && !back.contains("velocity_min_age"));
    let shipped = InsConfig::default();
    assert_eq!(shipped.velocity_window, 5);
    assert_eq!(shipped.velocity_min_age_us, 1_000_000);
}

/// A 5 s cut of the IMU and the fixes in which the vehicle turns from
/// (1.5, 1) to (−1.5, 1) m/s: the aided filter coasts over it at the old
/// velocity, so the check re-aligns on the fixes after it (unavailable for
/// `align_us`) instead of restarting shadows from the coasted state, whose
/// velocity part would compare 3 m/s of the turn with the GNSS.
#[test]
fn after_a_cut_the_check_realigns_before_it_compares() {
    let mut chk = InsCheck::new(InsConfig::default(), NavConfig::default()).unwrap();
    let mut buf = SampleBuffer::default();
    let (v0, v1) = (Vector3::new(1.5, 1.0, 0.0), Vector3::new(-1.5, 1.0, 0.0));
    let (cut_from, cut_to) = (30.0, 35.0);
    let mut after = Vec::new();
    for k in 1..=300u64 {
        let t_us = k * 200_000;
        let t_s = t_us as f64 * 1e-6;
        if t_s > cut_from && t_s <= cut_to {
            continue;
        }
        for i in 1..=10u64 {
            buf.push_imu(hover_sample(t_us - 200_000 + i * 20_000, 0.0));
        }
        buf.push_baro(BaroSample {
            t_us,
            pressure_hpa: 1013.25,
        });
        // The turn happens inside the cut.
        let (p, v) = if t_s <= cut_from {
            (v0 * t_s, v0)
        } else {
            (v0 * cut_from + v1 * (t_s - cut_from), v1)
        };
        let vel = GroundVelocity {
            en_m_s: [v.x, v.y],
            sigma_m_s: Some(0.1),
        };
        let s = chk.tick(t_us, Some(&p), Some(&vel), true, &mut buf);
        if t_s > cut_to {
            after.push((t_s, s, chk.status()));
        }
    }
    let realigned = cut_to + 6.0;
    for (t_s, s, st) in &after {
        if *t_s < realigned {
            assert!(s.is_none() && !st.is_available(), "{t_s} s: {s:?} {st:?}");
        }
    }
    let compared: Vec<f64> = after.iter().filter_map(|(_, s, _)| *s).collect();
    assert!(
        compared.len() > 60,
        "available again after the re-alignment"
    );
    let max = compared.iter().fold(0.0f64, |a, &b| a.max(b));
    assert!(max < 4.0, "max {max} after the cut");
}

#[test]
fn a_two_hertz_imu_is_too_slow() {
    let Flown {
        stats: s,
        status: st,
        ..
    } = Flight {
        secs: 30.0,
        imu_hz: 2,
        ..Flight::default()
    }
    .fly();
    assert!(s.iter().all(Option::is_none));
    assert!(
        st[100..]
            .iter()
            .all(|x| matches!(x, InsStatus::Unavailable(r) if r.starts_with("IMU"))),
        "{:?}",
        st[100]
    );
}

#[test]
fn a_bursty_lossy_imu_starves_the_shadows_and_the_check_says_so() {
    // 50 Hz, but 60 % of the samples lost in every other 2 s window: the
    // last second is often at 50 Hz (available by the one-second rule) while
    // every shadow's life averaged 35 Hz, under the 40 Hz the statistic is
    // calibrated for.
    let cfg = InsConfig {
        min_rate_hz: 40,
        ..InsConfig::default()
    };
    let mut chk = InsCheck::new(cfg, NavConfig::default()).unwrap();
    let mut buf = SampleBuffer::default();
    let mut starved = 0;
    for k in 1..=600u64 {
        let t_us = k * 200_000;
        for i in 1..=10u64 {
            let ts = t_us - 200_000 + i * 20_000;
            let lossy_window = (ts / 2_000_000) % 2 == 0;
            if lossy_window && (ts / 20_000) % 5 < 3 {
                continue;
            }
            buf.push_imu(hover_sample(ts, 0.0));
        }
        let p = Vector3::new(1.5, 1.0, 0.0) * (t_us as f64 * 1e-6);
        let s = chk.tick(t_us, Some(&p), None, true, &mut buf);
        if k > 100 {
            assert!(s.is_none(), "tick {k}: a statistic from starved shadows");
            starved += usize::from(
                chk.status()
                    == InsStatus::Unavailable(
                        "IMU too slow over the inertial shadows' life (a lossy stream)",
                    ),
            );
        }
    }
    assert!(starved > 100, "said on {starved} ticks");
}

#[test]
fn the_buffer_is_bounded() {
    let mut b = SampleBuffer::default();
    for t in 0..(MAX_SAMPLES_PER_TICK as u64 + 10) {
        b.push_baro(BaroSample {
            t_us: t,
            pressure_hpa: 1000.0,
        });
    }
    assert_eq!(b.drain_baro().count(), MAX_SAMPLES_PER_TICK);
    assert_eq!(b.dropped(), 10);
}
