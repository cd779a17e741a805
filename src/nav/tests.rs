//! Seeded tests of the filter against the generator of [`super::sim`].

use super::sim::{self, Event, Flight, FlightCfg, T0_US, TICK_US};
use super::*;

fn filter(cfg: NavConfig) -> NavFilter {
    match NavFilter::new(cfg) {
        Ok(f) => f,
        Err(e) => panic!("config: {e}"),
    }
}

/// Feeds the flight's events; `on_gnss(filter, report, k)` after the fix that
/// ends tick k−1 (truth index k). `baro`: feed the baro samples; `gnss`: feed
/// the fixes (else only the IMU).
pub(super) fn run(
    f: &mut NavFilter,
    fl: &Flight,
    baro: bool,
    gnss: bool,
    mut on_gnss: impl FnMut(&mut NavFilter, &GnssReport, usize),
) {
    let mut k = 0;
    for ev in &fl.events {
        match ev {
            Event::Imu(s) => {
                f.predict_imu(s).unwrap();
            }
            Event::Baro(b) => {
                if baro {
                    f.update_baro(b).unwrap();
                }
            }
            Event::Gnss(g) => {
                k += 1;
                if gnss {
                    let rep = f.update_gnss(g).unwrap();
                    on_gnss(f, &rep, k);
                }
            }
        }
    }
}

pub(super) fn init(f: &mut NavFilter, fl: &Flight) {
    f.initialise(&fl.init_fix, Some(&fl.init_baro)).unwrap();
}

/// Zero sensor errors, no aiding: velocity at tick ends equals the truth to
/// round-off. Position: the generator's eq 8 truth uses the tick's *end*
/// velocity, p_{k+1} = p_k + v_{k+1}·T, while the mechanisation integrates the
/// constant acceleration exactly, p_{k+1} = p_k + ½(v_k + v_{k+1})·T; the
/// difference per tick is ½·T·(v_k − v_{k+1}) and telescopes, so after tick K
/// the filter is off by exactly ½·T·(v_0 − v_K) (≤ T·|Δv| over the flight) —
/// asserted to round-off.
#[test]
fn mechanisation_reproduces_trajectory_without_errors() {
    let fl = sim::flight(11, &FlightCfg::exact(1500));
    let mut f = filter(NavConfig::default());
    init(&mut f, &fl);
    let t_s = TICK_US as f64 * 1e-6;
    let v0 = fl.truth[0].vel;
    let mut k = 0;
    let mut max_dv = 0.0f64;
    let mut max_dp = 0.0f64;
    let mut max_v = 0.0f64;
    for ev in &fl.events {
        match ev {
            Event::Imu(s) => {
                f.predict_imu(s).unwrap();
            }
            Event::Baro(_) => {}
            Event::Gnss(_) => {
                k += 1;
                let tr = &fl.truth[k];
                let x = f.state().unwrap();
                assert_eq!(x.t_us, tr.t_us);
                max_dv = max_dv.max((x.vel_enu_m_s - tr.vel).norm());
                let expected = 0.5 * t_s * (v0 - tr.vel);
                max_dp = max_dp.max((x.pos_enu_m - tr.pos - expected).norm());
                max_v = max_v.max(tr.vel.norm());
            }
        }
    }
    println!("mechanisation: max |Δv| {max_dv:.2e} m/s, max |Δp − ½T(v0−v)| {max_dp:.2e} m");
    assert!(max_v > 3.0, "the flight must move");
    assert!(max_dv < 1e-9, "velocity off by {max_dv}");
    assert!(max_dp < 1e-6, "position off by {max_dp}");
}

/// Aided nominal flight of 10 min with a drawn level-frame bias (σ 0.01).
/// Observability: with the bias fixed in the level frame and the attitude
/// exact (this generator), δb_a is a constant ENU acceleration and is
/// observable on all three axes from the position fixes alone, manoeuvres or
/// not; with a real attitude error δθ the horizontal b_a would absorb g·δθ and
/// only yaw manoeuvres separate the two (Groves ch. 14). The vertical also sees
/// the baro. How far it converges is set by the noise: the VRW (q_v) against
/// the bias random walk (q_b) gives a steady state of roughly
/// σ_b² ≈ 2·√(q_v·q_b) (window τ ≈ √(q_v/q_b) ≈ 33 s), i.e. ≈ 0.005 m/s² with
/// the defaults: the default bias RW deliberately lets the bias move by its σ
/// in a few minutes, so the filter never claims better. Asserted with the
/// defaults: σ_b at 2 min below half its prior and the errors within 3σ at 2,
/// 5 and 10 min. With a constant-bias model (bias RW 1e-5, the simulator's
/// truth) σ_b keeps shrinking (~√(q_v/t)): at 10 min below 0.0015 and every
/// axis within 3σ and within 0.003 m/s².
#[test]
fn accel_bias_converges_on_aided_flight() {
    let constant = NavConfig {
        accel_bias_random_walk_m_s2_sqrt_s: 1e-5,
        ..NavConfig::default()
    };
    for (label, cfg) in [("default", NavConfig::default()), ("constant", constant)] {
        for seed in [21u64, 22, 23] {
            let fl = sim::flight(seed, &FlightCfg::nominal(3000));
            let mut f = filter(cfg);
            init(&mut f, &fl);
            let mut at = Vec::new();
            run(&mut f, &fl, true, true, |f, _, k| {
                if [600, 1500, 3000].contains(&k) {
                    let x = f.state().unwrap();
                    at.push((
                        k,
                        x.accel_bias_enu_m_s2 - fl.bias,
                        x.accel_bias_sigma_m_s2(),
                    ));
                }
            });
            for (k, e, s) in &at {
                println!(
                    "bias {label} seed {seed} t {:>3.0} s: drawn {:+.4} {:+.4} {:+.4}, error {:+.5} {:+.5} {:+.5}, σ {:.5} {:.5} {:.5} m/s²",
                    *k as f64 * 0.2,
                    fl.bias.x,
                    fl.bias.y,
                    fl.bias.z,
                    e.x,
                    e.y,
                    e.z,
                    s.x,
                    s.y,
                    s.z
                );
                for i in 0..3 {
                    assert!(
                        e[i].abs() < 3.0 * s[i],
                        "{label} axis {i}: error {} vs σ {}",
                        e[i],
                        s[i]
                    );
                }
            }
            let (_, e, s) = at[2];
            for i in 0..3 {
                if label == "default" {
                    assert!(at[0].2[i] < 0.005, "axis {i}: σ at 2 min {}", at[0].2[i]);
                } else {
                    assert!(s[i] < 0.0015, "axis {i}: σ {}", s[i]);
                    assert!(
                        s[i] < at[1].2[i] && at[1].2[i] < at[0].2[i],
                        "σ must shrink"
                    );
                    assert!(e[i].abs() < 0.003, "axis {i}: error {}", e[i]);
                }
            }
        }
    }
}

/// χ² consistency: 20 seeded nominal flights of 5 min, position-only fixes;
/// the mean NIS of the GNSS position updates after a 30 s burn-in must lie in
/// the 95 % interval of the mean of N χ²(3) draws, 3 ± 1.96·√(6/N).
#[test]
fn gnss_nis_is_chi2_consistent_over_20_flights() {
    let mut sum = 0.0;
    let mut n = 0usize;
    let mut per_flight = Vec::new();
    for seed in 100..120u64 {
        let fl = sim::flight(seed, &FlightCfg::nominal(1500));
        let mut f = filter(NavConfig::default());
        init(&mut f, &fl);
        let (mut s, mut m) = (0.0, 0usize);
        run(&mut f, &fl, true, true, |_, rep, k| {
            assert_eq!(rep.dof, 3);
            assert!(rep.applied);
            if k > 150 {
                s += rep.nis;
                m += 1;
            }
        });
        per_flight.push(s / m as f64);
        sum += s;
        n += m;
    }
    let mean = sum / n as f64;
    let half = 1.96 * (6.0 / n as f64).sqrt();
    println!(
        "NIS: mean {mean:.4} over {n} updates (95 % bounds {:.4}–{:.4}); per flight min {:.3} max {:.3}",
        3.0 - half,
        3.0 + half,
        per_flight.iter().cloned().fold(f64::INFINITY, f64::min),
        per_flight.iter().cloned().fold(0.0, f64::max)
    );
    assert!(
        (mean - 3.0).abs() < half,
        "mean NIS {mean} outside 3 ± {half}"
    );
}

/// The same with velocity in the fixes: joint NIS has 6 dof.
#[test]
fn gnss_nis_with_velocity_has_six_dof_and_is_consistent() {
    let mut sum = 0.0;
    let mut n = 0usize;
    for seed in 200..210u64 {
        let mut cfg = FlightCfg::nominal(1000);
        cfg.gnss_vel_m_s = Some(0.1);
        let fl = sim::flight(seed, &cfg);
        let mut f = filter(NavConfig::default());
        init(&mut f, &fl);
        run(&mut f, &fl, true, true, |_, rep, k| {
            assert_eq!(rep.dof, 6);
            assert!(rep.vel.is_some());
            if k > 150 {
                sum += rep.nis;
                n += 1;
            }
        });
    }
    let mean = sum / n as f64;
    let half = 1.96 * (12.0 / n as f64).sqrt();
    println!("NIS (pos+vel): mean {mean:.4} over {n} updates (95 % bounds ±{half:.4} around 6)");
    assert!(
        (mean - 6.0).abs() < half,
        "mean NIS {mean} outside 6 ± {half}"
    );
}

/// Unaided (GNSS untrusted from the start, baro on): the horizontal σ_p of
/// the filter follows σ_p² = σ_p0² + σ_v0²t² + ¼σ_b²t⁴ + q_v t³/3 + q_b t⁵/20
/// (the bias term ½σ_b t² dominates: 18 m at 60 s for σ_b = 0.01), and the
/// actual errors of 20 seeded flights are covered by it: the mean of (e/σ)²
/// over 40 horizontal axis-draws lies within the 95 % interval of χ²(40)/40,
/// [0.60, 1.48].
/// The generator's attitude is exact here, so the attitude-error states are
/// given a negligible prior (their share of σ_p is then < 1e-6 of it) and σ_p
/// follows the bias-only formula; `attitude_error_is_learnt_from_the_turns`
/// covers them.
#[test]
fn unaided_drift_grows_with_bias_and_sigma_covers_it() {
    let cfgn = NavConfig {
        init_attitude_roll_pitch_sigma_deg: 1e-9,
        init_attitude_yaw_sigma_deg: 1e-9,
        ..NavConfig::default()
    };
    let ticks = 300;
    let t = ticks as f64 * 0.2;
    let mut z2 = Vec::new();
    let mut sig = 0.0;
    for seed in 300..320u64 {
        let mut cfg = FlightCfg::nominal(ticks);
        cfg.gnss_vel_m_s = Some(0.05);
        let fl = sim::flight(seed, &cfg);
        let mut f = filter(cfgn);
        init(&mut f, &fl);
        f.set_gnss_trusted(false);
        run(&mut f, &fl, true, true, |_, rep, _| assert!(!rep.applied));
        let x = f.state().unwrap();
        let e = x.pos_enu_m - fl.truth[ticks].pos;
        let s = x.pos_sigma_m();
        for i in 0..2 {
            z2.push((e[i] / s[i]).powi(2));
        }
        // analytic σ_p (east) from the initial P and the noise densities
        let sp0 = fl.init_fix.h_acc_m;
        let sv0 = 0.05f64;
        let sb = cfgn.init_accel_bias_sigma_m_s2;
        let qv = cfgn.velocity_random_walk_m_s_sqrt_s.powi(2);
        let qb = cfgn.accel_bias_random_walk_m_s2_sqrt_s.powi(2);
        let var = sp0 * sp0
            + sv0 * sv0 * t * t
            + 0.25 * sb * sb * t.powi(4)
            + qv * t.powi(3) / 3.0
            + qb * t.powi(5) / 20.0;
        let rel = (s.x - var.sqrt()).abs() / var.sqrt();
        assert!(rel < 0.01, "σ_p east {} vs analytic {}", s.x, var.sqrt());
        sig = s.x;
    }
    let mean = z2.iter().sum::<f64>() / z2.len() as f64;
    println!(
        "unaided 60 s: σ_p {sig:.2} m (½σ_b t² = {:.2} m), mean (e/σ)² {mean:.3} over {} draws",
        0.5 * 0.01 * t * t,
        z2.len()
    );
    assert!((0.60..=1.48).contains(&mean), "mean (e/σ)² {mean}");
}

fn corrupt(fl: &Flight, t0_us: u64, drag_m_s: f64) -> Vec<Event> {
    fl.events
        .iter()
        .map(|ev| match ev {
            Event::Gnss(g) if g.t_us > t0_us => {
                let mut g = *g;
                g.pos_enu_m.x += drag_m_s * (g.t_us - t0_us) as f64 * 1e-6;
                Event::Gnss(g)
            }
            e => *e,
        })
        .collect()
}

/// Fixes after t0 dragged at 1 m/s east. Filter A applies them all, then rolls
/// back to t0; filter B stops trusting GNSS right after the fix at t0. Their
/// final states must agree to round-off (same operations in the same order),
/// and A must have been dragged before the rollback.
#[test]
fn rollback_equals_twin_that_ran_unaided_from_t0() {
    let mut fl = sim::flight(31, &FlightCfg::nominal(600));
    let t0 = fl.truth[400].t_us;
    fl.events = corrupt(&fl, t0, 1.0);
    let mut a = filter(NavConfig::default());
    let mut b = filter(NavConfig::default());
    init(&mut a, &fl);
    init(&mut b, &fl);
    run(&mut a, &fl, true, true, |_, _, _| {});
    run(&mut b, &fl, true, true, |f, _, k| {
        if k == 400 {
            f.set_gnss_trusted(false);
        }
    });
    let xa = *a.state().unwrap();
    let xb = *b.state().unwrap();
    let dragged = (xa.pos_enu_m - xb.pos_enu_m).norm();
    assert!(dragged > 5.0, "the drag must have moved A: {dragged}");
    let rb = a.rollback_to(t0).unwrap();
    println!("rollback: {rb:?}, A was dragged {dragged:.1} m from B");
    assert_eq!(rb.reached_us, t0);
    assert!(!rb.limited);
    assert_eq!(rb.dropped_gnss, 200);
    assert_eq!(rb.replayed_imu, 2000);
    assert_eq!(rb.replayed_baro, 2000);
    assert!(!a.gnss_trusted());
    let xa = *a.state().unwrap();
    assert_eq!(xa.t_us, xb.t_us);
    let d = (xa.pos_enu_m - xb.pos_enu_m).norm()
        + (xa.vel_enu_m_s - xb.vel_enu_m_s).norm()
        + (xa.accel_bias_enu_m_s2 - xb.accel_bias_enu_m_s2).norm()
        + (xa.baro_bias_m - xb.baro_bias_m).abs()
        + (xa.cov - xb.cov).abs().max();
    println!("rollback: |A − B| after re-propagation {d:.2e}");
    assert!(d < 1e-9, "rolled-back A differs from B by {d}");
    // The rewritten states after t0 are unaided: a second rollback to a time in
    // between lands on B's state at that epoch.
    let mid = fl.truth[500].t_us;
    let s = *a.state_at_or_before(mid).unwrap();
    assert_eq!(s.state().t_us, mid);
    assert!(!s.gnss_applied());
    // continuing after the rollback works on both alike
    let later = sim::flight(31, &FlightCfg::nominal(601));
    if let Some(Event::Imu(s)) = later
        .events
        .iter()
        .rev()
        .find(|e| matches!(e, Event::Imu(_)))
    {
        assert_eq!(a.predict_imu(s), b.predict_imu(s));
    }
}

/// Small buffers (2 s): capacities stay fixed, the oldest entries are dropped,
/// and a rollback to before the buffer restores the oldest usable state and
/// says so.
#[test]
fn ring_capacity_is_fixed_and_rollback_beyond_reports_limit() {
    let cfg = NavConfig {
        buffer_duration_s: 2.0,
        max_imu_rate_hz: 50.0,
        max_baro_rate_hz: 50.0,
        max_gnss_rate_hz: 5.0,
        ..NavConfig::default()
    };
    let fl = sim::flight(41, &FlightCfg::nominal(100));
    let mut f = filter(cfg);
    init(&mut f, &fl);
    let (cs, cr) = f.buffer_capacities();
    assert_eq!((cs, cr), (11, 201));
    run(&mut f, &fl, true, true, |_, _, _| {});
    assert_eq!(f.buffered_raw(), 201);
    assert_eq!(f.buffered_states().count(), 11);
    let oldest = f.buffered_states().next().unwrap().state().t_us;
    let newest = f.buffered_states().last().unwrap().state().t_us;
    assert_eq!(newest, fl.truth[100].t_us);
    assert_eq!(oldest, fl.truth[90].t_us, "the 11 newest epochs are kept");
    let rb = f.rollback_to(T0_US).unwrap();
    assert!(rb.limited);
    assert_eq!(rb.requested_us, T0_US);
    assert_eq!(rb.reached_us, oldest);
    assert_eq!(rb.replayed_imu + rb.replayed_baro, 200);
    assert_eq!(f.buffer_capacities(), (11, 201));
    // within the buffer: not limited
    let rb = f.rollback_to(fl.truth[95].t_us).unwrap();
    assert!(!rb.limited);
    assert_eq!(rb.reached_us, fl.truth[95].t_us);
}

#[test]
fn non_finite_inputs_are_rejected_and_leave_the_state_untouched() {
    let fl = sim::flight(51, &FlightCfg::nominal(20));
    let mut f = filter(NavConfig::default());
    assert_eq!(
        f.predict_imu(&ImuSample {
            t_us: 1,
            specific_force_frd_m_s2: nalgebra::Vector3::zeros(),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: 0.0
        }),
        Err(NavError::NotInitialised)
    );
    init(&mut f, &fl);
    run(&mut f, &fl, true, true, |_, _, _| {});
    let before = f.snapshot();
    let raw_before = f.buffered_raw();
    let states_before = f.buffered_states().count();
    let t = before.state().t_us;
    let good = ImuSample {
        t_us: t + 20_000,
        specific_force_frd_m_s2: nalgebra::Vector3::new(0.0, 0.0, -G0_M_S2),
        roll_rad: 0.0,
        pitch_rad: 0.0,
        yaw_rad: 0.0,
    };
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut s = good;
        s.specific_force_frd_m_s2.y = bad;
        assert!(matches!(f.predict_imu(&s), Err(NavError::NonFinite { .. })));
        let mut s = good;
        s.yaw_rad = bad;
        assert!(matches!(f.predict_imu(&s), Err(NavError::NonFinite { .. })));
        let mut g = fl.init_fix;
        g.pos_enu_m.z = bad;
        assert!(matches!(f.update_gnss(&g), Err(NavError::NonFinite { .. })));
        let mut g = fl.init_fix;
        g.vel_enu_m_s = Some(nalgebra::Vector3::new(bad, 0.0, 0.0));
        assert!(matches!(f.update_gnss(&g), Err(NavError::NonFinite { .. })));
        let mut g = fl.init_fix;
        g.h_acc_m = bad;
        assert!(matches!(
            f.update_gnss(&g),
            Err(NavError::InvalidAccuracy { .. })
        ));
        let b = BaroSample {
            t_us: t,
            pressure_hpa: bad,
        };
        assert!(matches!(
            f.update_baro(&b),
            Err(NavError::NonFinite { .. }) | Err(NavError::InvalidPressure { .. })
        ));
        assert!(matches!(
            f.initialise(&g, None),
            Err(NavError::InvalidAccuracy { .. })
        ));
    }
    let mut g = fl.init_fix;
    g.v_acc_m = -1.0;
    assert!(matches!(
        f.update_gnss(&g),
        Err(NavError::InvalidAccuracy { .. })
    ));
    assert!(matches!(
        f.update_baro(&BaroSample {
            t_us: t,
            pressure_hpa: 0.0
        }),
        Err(NavError::InvalidPressure { .. })
    ));
    // dt ≤ 0
    let mut s = good;
    s.t_us = t;
    assert_eq!(
        f.predict_imu(&s),
        Err(NavError::NotAfter {
            t_us: t,
            filter_us: t
        })
    );
    s.t_us = t - 1;
    assert!(matches!(f.predict_imu(&s), Err(NavError::NotAfter { .. })));
    assert_eq!(f.snapshot(), before, "rejected inputs changed the state");
    assert_eq!(f.buffered_raw(), raw_before);
    assert_eq!(f.buffered_states().count(), states_before);
    // a good sample is accepted
    assert_eq!(f.predict_imu(&good), Ok(ImuStep::Integrated { dt_s: 0.02 }));
}

/// A stamp jump over `max_imu_dt_s` is a gap: not integrated (the state coasts
/// at constant velocity), P grows, it is counted; the next sample integrates.
#[test]
fn imu_gap_is_reported_and_not_integrated() {
    let fl = sim::flight(52, &FlightCfg::nominal(20));
    let mut f = filter(NavConfig::default());
    init(&mut f, &fl);
    run(&mut f, &fl, true, true, |_, _, _| {});
    let x0 = *f.state().unwrap();
    // a wild acceleration that must not be integrated across the gap
    let s = ImuSample {
        t_us: x0.t_us + 1_000_000,
        specific_force_frd_m_s2: nalgebra::Vector3::new(50.0, 0.0, -G0_M_S2),
        roll_rad: 0.0,
        pitch_rad: 0.0,
        yaw_rad: 0.0,
    };
    assert_eq!(f.predict_imu(&s), Ok(ImuStep::Gap { dt_s: 1.0 }));
    assert_eq!(f.gaps(), 1);
    let x1 = *f.state().unwrap();
    assert_eq!(x1.vel_enu_m_s, x0.vel_enu_m_s);
    assert!((x1.pos_enu_m - (x0.pos_enu_m + x0.vel_enu_m_s)).norm() < 1e-12);
    assert!(x1.cov[(0, 0)] > x0.cov[(0, 0)]);
    // The unseen manoeuvre: δv and δp widened by at least (a·dt)² and (½a·dt²)²,
    // uncorrelated with everything else; the biases keep their σ.
    let a = NavConfig::default().gap_accel_sigma_m_s2;
    for i in 0..6 {
        let floor = if i < 3 { (0.5 * a).powi(2) } else { a * a };
        assert!(x1.cov[(i, i)] >= floor, "{i}: {}", x1.cov[(i, i)]);
        for j in (0..10).filter(|&j| j != i) {
            assert_eq!(x1.cov[(i, j)], 0.0, "({i}, {j})");
        }
    }
    // (Their random walks over the 1 s gap, no more.)
    let c = NavConfig::default();
    for i in 6..10 {
        let rw = if i < 9 {
            c.accel_bias_random_walk_m_s2_sqrt_s
        } else {
            c.baro_bias_random_walk_m_sqrt_s
        };
        let grew = x1.cov[(i, i)] - x0.cov[(i, i)];
        assert!((grew - rw * rw).abs() < 1e-12, "{i}: grew {grew}");
    }
    let mut s2 = s;
    s2.t_us += 20_000;
    assert!(matches!(f.predict_imu(&s2), Ok(ImuStep::Integrated { .. })));
}

/// Untrusted GNSS: innovation and NIS computed against the prediction, the
/// state is not changed by the fix; trusted again, the same fix moves it.
#[test]
fn untrusted_gnss_reports_nis_but_does_not_update() {
    let fl = sim::flight(61, &FlightCfg::nominal(50));
    let mut f = filter(NavConfig::default());
    init(&mut f, &fl);
    run(&mut f, &fl, true, true, |_, _, _| {});
    let mut g = fl.init_fix;
    g.pos_enu_m = f.state().unwrap().pos_enu_m + nalgebra::Vector3::new(30.0, 0.0, 0.0);
    f.set_gnss_trusted(false);
    let x0 = *f.state().unwrap();
    let pure = f.gnss_innovation(&g).unwrap();
    let rep = f.update_gnss(&g).unwrap();
    assert!(!rep.applied);
    assert_eq!(rep.nis, pure.nis);
    assert!((rep.pos.nu.x - 30.0).abs() < 1e-9);
    assert!(rep.nis > 50.0);
    assert_eq!(*f.state().unwrap(), x0);
    f.set_gnss_trusted(true);
    let rep = f.update_gnss(&g).unwrap();
    assert!(rep.applied);
    assert!(f.state().unwrap().pos_enu_m.x > x0.pos_enu_m.x + 1.0);
}

#[test]
fn isa_height_inverts_the_generator_pressure() {
    for h in [-50.0f64, 0.0, 10.0, 123.4, 2000.0] {
        let p = sim::P_HOME_HPA * (1.0 - 2.25577e-5 * h).powf(5.25588);
        assert!((isa_height_m(p, sim::P_HOME_HPA) - h).abs() < 1e-6);
    }
    // ~8.3 m per hPa near sea level
    let dh = isa_height_m(1012.25, 1013.25);
    assert!((dh - 8.3).abs() < 0.2, "{dh}");
}

#[test]
fn config_fails_closed_and_reset_empties_buffers() {
    for bad in [0.0, -1.0, f64::NAN] {
        let cfg = NavConfig {
            baro_noise_m: bad,
            ..NavConfig::default()
        };
        assert_eq!(
            NavFilter::new(cfg).err(),
            Some(NavError::InvalidConfig {
                field: "baro_noise_m"
            })
        );
    }
    let fl = sim::flight(71, &FlightCfg::nominal(10));
    let mut f = filter(NavConfig::default());
    init(&mut f, &fl);
    run(&mut f, &fl, true, true, |_, _, _| {});
    assert!(f.buffered_raw() > 0);
    f.reset();
    assert!(f.state().is_none());
    assert_eq!(f.buffered_raw(), 0);
    assert_eq!(f.rollback_to(0), Err(NavError::NotInitialised));
}

/// Issue 14's rollback, as the monitor does it: a seeded flight whose fixes are
/// dragged at 1 m/s from a change point t_c on (the ramp starts at t_c, 28 s of
/// spoofed fixes applied before the rollback). Filter A applies every fix, then
/// freezes its accelerometer bias and rolls back to t_c; filter B stops trusting
/// GNSS and freezes its bias right after the fix at t_c and never sees a spoofed
/// fix. After the re-propagation A equals B to round-off (state and covariance),
/// its bias is the pre-attack estimate, P_bb did not move and both stay equal
/// while they go on unaided with baro.
#[test]
fn frozen_bias_rollback_equals_a_filter_that_never_saw_the_spoofed_fixes() {
    for seed in [61u64, 62, 63] {
        let mut fl = sim::flight(seed, &FlightCfg::nominal(700));
        let kc = 460;
        let tc = fl.truth[kc].t_us;
        fl.events = corrupt(&fl, tc, 1.0);
        let mut a = filter(NavConfig::default());
        let mut b = filter(NavConfig::default());
        init(&mut a, &fl);
        init(&mut b, &fl);
        let mut bias_at_tc = None;
        run(&mut a, &fl, true, true, |_, _, _| {});
        run(&mut b, &fl, true, true, |f, _, k| {
            if k == kc {
                f.set_gnss_trusted(false);
                f.set_accel_bias_frozen(true);
                bias_at_tc = Some(*f.state().unwrap());
            }
        });
        let pre = bias_at_tc.unwrap();
        let dragged = (a.state().unwrap().pos_enu_m - b.state().unwrap().pos_enu_m).norm();
        assert!(dragged > 5.0, "the drag must have moved A: {dragged}");
        a.set_accel_bias_frozen(true);
        let rb = a.rollback_to(tc).unwrap();
        assert_eq!(rb.reached_us, tc);
        assert!(!rb.limited);
        assert_eq!(rb.dropped_gnss, 700 - kc);
        let (xa, xb) = (*a.state().unwrap(), *b.state().unwrap());
        let d = (xa.pos_enu_m - xb.pos_enu_m).norm()
            + (xa.vel_enu_m_s - xb.vel_enu_m_s).norm()
            + (xa.accel_bias_enu_m_s2 - xb.accel_bias_enu_m_s2).norm()
            + (xa.baro_bias_m - xb.baro_bias_m).abs()
            + (xa.cov - xb.cov).abs().max();
        println!("seed {seed}: dragged {dragged:.1} m, |A − B| after rollback {d:.2e}");
        assert!(d < 1e-9, "rolled-back A differs from B by {d}");
        // Frozen: the bias is the pre-attack estimate, its covariance unchanged by
        // 28 s of baro updates and propagation.
        assert_eq!(xa.accel_bias_enu_m_s2, pre.accel_bias_enu_m_s2);
        let pbb = |x: &NavState| x.cov.fixed_view::<3, 3>(6, 6).into_owned();
        assert!((pbb(&xa) - pbb(&pre)).abs().max() < 1e-15);
        // The position σ grew unaided.
        assert!(xa.pos_sigma_m().x > pre.pos_sigma_m().x);
    }
}

/// The published attitude's constant error (the simulator's grade: roll/pitch
/// σ 0.1°, yaw σ 1°) on 12 seeded 5-min flights with turns every 20 s: aided
/// for 2 min, then GNSS untrusted and the bias and attitude error frozen, as
/// after a rollback, for 30 s. Asserted: the estimate of ε is within 3σ of the
/// drawn error on every axis at the switch, the yaw σ shrank below half its 1°
/// prior (accelerations make it observable: J's yaw column is ẑ × C·f), and
/// the unaided horizontal error 30 s on is smaller with the states than with a
/// filter that cannot estimate them (priors 1e-9°): the mean squared error at
/// most half of it. The level-frame bias alone absorbs g·δθ along one heading
/// only; the turns separate the two (Groves ch. 14).
#[test]
fn attitude_error_is_learnt_from_the_turns() {
    let blind = NavConfig {
        init_attitude_roll_pitch_sigma_deg: 1e-9,
        init_attitude_yaw_sigma_deg: 1e-9,
        ..NavConfig::default()
    };
    let (aided_ticks, unaided_ticks) = (600usize, 150usize);
    let mut cfg = FlightCfg::nominal(aided_ticks + unaided_ticks);
    cfg.gnss_vel_m_s = Some(0.1);
    cfg.attitude_sigma_deg = (0.1, 1.0);
    let (mut e2_with, mut e2_blind) = (0.0, 0.0);
    for seed in 400..412u64 {
        let fl = sim::flight(seed, &cfg);
        for (label, nav) in [("with", NavConfig::default()), ("blind", blind)] {
            let mut f = filter(nav);
            init(&mut f, &fl);
            run(&mut f, &fl, true, true, |f, _, k| {
                if k != aided_ticks {
                    return;
                }
                let x = f.state().unwrap();
                if label == "with" {
                    let (e, s) = (
                        x.attitude_error_rad - fl.attitude_error,
                        x.attitude_error_sigma_rad(),
                    );
                    for i in 0..3 {
                        assert!(
                            e[i].abs() < 3.0 * s[i],
                            "seed {seed} axis {i}: error {} vs σ {}",
                            e[i],
                            s[i]
                        );
                    }
                    assert!(s.z < 0.5f64.to_radians(), "yaw σ {}", s.z);
                }
                f.set_gnss_trusted(false);
                f.set_accel_bias_frozen(true);
            });
            let x = f.state().unwrap();
            let e = (x.pos_enu_m - fl.truth[aided_ticks + unaided_ticks].pos).xy();
            match label {
                "with" => e2_with += e.norm_squared(),
                _ => e2_blind += e.norm_squared(),
            }
        }
    }
    let (rw, rb) = ((e2_with / 12.0).sqrt(), (e2_blind / 12.0).sqrt());
    println!(
        "unaided 30 s after 2 min aided: rms horizontal error {rw:.2} m with the attitude states, {rb:.2} m without"
    );
    assert!(e2_with < 0.5 * e2_blind, "{rw} m vs {rb} m");
}
