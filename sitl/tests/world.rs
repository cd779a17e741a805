//! World::step: determinism, the estimator's sources, the held fix, the
//! outcomes, and what the observation carries.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use driftguard_sitl::flow::FlowParams;
use driftguard_sitl::gnss::AttackKind;
use driftguard_sitl::scenario::{PAPER_TOML, Scenario};
use driftguard_sitl::world::{
    Aiding, Command, EXTNAV_FRESH_S, ExternalNav, Observation, Outcome, Source, World,
};
use nalgebra::Vector3;

fn paper() -> Scenario {
    Scenario::paper().unwrap()
}

fn edited(from: &str, to: &str) -> Scenario {
    assert!(PAPER_TOML.contains(from), "{from}");
    Scenario::from_toml_str(&PAPER_TOML.replacen(from, to, 1), "edited").unwrap()
}

fn run(s: &Scenario, seed: u64, n: usize) -> Vec<Observation> {
    let mut w = World::new(s, None, seed).unwrap();
    let mut out = vec![w.observation().clone()];
    for _ in 0..n {
        out.push(w.step(&Command::Flow(FlowParams::nominal())).clone());
    }
    out
}

#[test]
fn same_seed_same_observations_other_seed_differs() {
    let s = paper();
    let a = run(&s, 42, 150);
    let b = run(&s, 42, 150);
    assert_eq!(a, b);
    let c = run(&s, 43, 150);
    assert_ne!(a[150].gnss.pos_enu_m, c[150].gnss.pos_enu_m);
    assert_ne!(a[0].truth.pos_enu_m, c[0].truth.pos_enu_m, "start jitter");
}

#[test]
fn perceived_fix_is_noisy_but_close_and_has_diagnostics() {
    let obs = run(&paper(), 7, 200);
    let mut sum2 = 0.0;
    for o in &obs {
        let fix = o.gnss.solve.as_ref().unwrap();
        assert!(fix.sats >= 5, "step {}: {} sats", o.step, fix.sats);
        assert!(fix.iterations >= 1 && fix.iterations <= 10);
        assert!(fix.gdop.is_finite() && fix.chi2.is_finite());
        assert_eq!(o.gnss.last_good_step, Some(o.step));
        let e = (o.gnss.pos_enu_m - o.truth.pos_enu_m).norm();
        assert!(e < 15.0, "step {}: perceived error {e}", o.step);
        sum2 += e * e;
    }
    let rms = (sum2 / obs.len() as f64).sqrt();
    // σ = 1 m per pseudorange → a few metres of 3-D error, not zero.
    assert!(rms > 0.5 && rms < 6.0, "rms perceived error {rms}");
    // The estimator (GNSS-aided inertial) is smoother than the raw fix.
    let est2: f64 = obs[20..]
        .iter()
        .map(|o| (o.estimator.pos_enu_m - o.truth.pos_enu_m).norm_squared())
        .sum();
    let est_rms = (est2 / (obs.len() - 20) as f64).sqrt();
    assert!(est_rms < rms, "estimator rms {est_rms} vs fix rms {rms}");
}

#[test]
fn fix_is_held_when_the_solve_fails() {
    // An 89° mask leaves no satellite: every solve fails, the start is held.
    let s = edited("elevation_mask_deg = 10.0", "elevation_mask_deg = 89.0");
    let obs = run(&s, 1, 20);
    for o in &obs {
        assert!(o.gnss.solve.is_err());
        assert_eq!(o.gnss.last_good_step, None);
        assert_eq!(o.gnss.pos_enu_m, obs[0].truth.pos_enu_m);
    }
}

#[test]
fn inertial_source_dead_reckons_with_growing_error() {
    let s = paper();
    let mut errs = Vec::new();
    for seed in 0..20 {
        let mut w = World::new(&s, None, seed).unwrap();
        for _ in 0..50 {
            w.step(&Command::Flow(FlowParams::nominal()));
        }
        w.set_source(Source::Inertial);
        assert_eq!(w.observation().estimator.source, Source::Inertial);
        let mut e = [0.0; 2];
        for k in 1..=150 {
            let o = w.step(&Command::Flow(FlowParams::nominal()));
            assert_eq!(o.estimator.source, Source::Inertial);
            // Navigation now runs on the inertial estimate.
            assert_eq!(o.nav_pos_enu_m(), o.estimator.pos_enu_m);
            if k == 10 {
                e[0] = (o.estimator.pos_enu_m - o.truth.pos_enu_m).norm();
            }
            if k == 150 {
                e[1] = (o.estimator.pos_enu_m - o.truth.pos_enu_m).norm();
                assert!((o.inertial.since_correction_s - 30.0).abs() < 1e-9);
            }
        }
        errs.push(e);
    }
    let early: f64 = errs.iter().map(|e| e[0]).sum::<f64>() / 20.0;
    let late: f64 = errs.iter().map(|e| e[1]).sum::<f64>() / 20.0;
    assert!(
        late > 3.0 * early,
        "error after 2 s {early:.2} m, after 30 s {late:.2} m"
    );
}

#[test]
fn switching_back_to_gnss_resumes_corrections() {
    let mut w = World::new(&paper(), None, 3).unwrap();
    w.set_source(Source::Inertial);
    for _ in 0..100 {
        w.step(&Command::Flow(FlowParams::nominal()));
    }
    w.set_source(Source::Gnss);
    for _ in 0..40 {
        w.step(&Command::Flow(FlowParams::nominal()));
    }
    let o = w.observation();
    assert_eq!(o.inertial.since_correction_s, 0.0);
    assert!((o.estimator.pos_enu_m - o.truth.pos_enu_m).norm() < 5.0);
}

#[test]
fn outcomes_are_judged_on_the_truth() {
    let s = paper();
    // Straight down: leaves the arena through the ground.
    let mut w = World::new(&s, None, 0).unwrap();
    while w.outcome().is_none() {
        w.step(&Command::Velocity(Vector3::new(0.0, 0.0, -3.0)));
    }
    assert_eq!(w.outcome(), Some(Outcome::LeftArena));
    assert!(w.observation().truth.pos_enu_m.z < 0.0);
    // Hovering: time out at max_steps.
    let s = edited("max_steps = 500", "max_steps = 30");
    let mut w = World::new(&s, None, 0).unwrap();
    while w.outcome().is_none() {
        w.step(&Command::Velocity(Vector3::zeros()));
    }
    assert_eq!(w.outcome(), Some(Outcome::Timeout));
    assert_eq!(w.observation().step, 30);
    // After the outcome the simulation goes on; the outcome stays latched.
    let before = w.observation().clone();
    w.step(&Command::Velocity(Vector3::new(0.0, 0.0, -3.0)));
    assert_eq!(w.observation().step, 31);
    assert!(w.observation().truth.pos_enu_m.z < before.truth.pos_enu_m.z);
    assert_eq!(w.outcome(), Some(Outcome::Timeout));
}

#[test]
fn time_is_step_times_dt_and_obstacle_track_follows_truth() {
    let mut w = World::new(&paper(), None, 5).unwrap();
    for k in 1..=120u32 {
        let o = w.step(&Command::Flow(FlowParams::nominal()));
        assert_eq!(o.step, k);
        assert_eq!(o.t_s, f64::from(k) * 0.2);
    }
    let o = w.observation();
    let truth = w.obstacle().pos_at(o.t_s);
    assert!((o.obstacle.pos_enu_m - truth).norm() < 0.01);
    assert!(!o.attack_active);
    assert!((o.obstacle.radius_m - 10.0).abs() < 1e-12);
}

#[test]
fn attack_changes_nothing_before_onset_then_drags_the_fix_to_the_origin() {
    use driftguard_sitl::gnss::AttackKind;
    let s = paper();
    let mut nominal = World::new(&s, None, 21).unwrap();
    let mut spoofed = World::new(&s, Some(AttackKind::Drift), 21).unwrap();
    let cmd = Command::Flow(FlowParams::nominal());
    for k in 1..=170u32 {
        let a = nominal.step(&cmd).clone();
        let b = spoofed.step(&cmd).clone();
        if k < 100 {
            // Separate RNG streams: the spoofer's presence shifts no draw.
            assert_eq!(a, b, "step {k}");
        } else {
            assert!(b.attack_active, "step {k}");
            assert!(!a.attack_active);
        }
        if k >= 150 {
            // α = 1: the perceived position is the target (the origin = home)
            // while the truth is far from it.
            assert!(
                b.gnss.pos_enu_m.norm() < 10.0,
                "step {k}: {:?}",
                b.gnss.pos_enu_m
            );
            assert!(b.truth.pos_enu_m.norm() > 60.0, "step {k}");
            // Self-consistent ranges: χ² stays that of noise (dof ≈ sats − 4).
            let fix = b.gnss.solve.as_ref().unwrap();
            assert!(fix.chi2 < 40.0, "step {k}: chi2 {}", fix.chi2);
        }
    }
}

#[test]
fn action_command_is_the_decoded_flow_and_eq9_state_is_geometric() {
    let s = paper();
    let a = [0.2, -0.4, 0.9];
    let mut w1 = World::new(&s, None, 8).unwrap();
    let mut w2 = World::new(&s, None, 8).unwrap();
    for _ in 0..60 {
        let o1 = w1.step(&Command::Action(a)).clone();
        let o2 = w2.step(&Command::Flow(FlowParams::from_action(a)));
        assert_eq!(&o1, o2);
    }
    let o = w1.observation();
    let phi = o.eq9_state(&w1.goal_enu_m());
    let surf = Vector3::new(phi[0], phi[1], phi[2]);
    let d = (o.obstacle.pos_enu_m - o.gnss.pos_enu_m).norm();
    assert!((surf.norm() - (d - 10.0).abs()).abs() < 1e-9);
    let g = Vector3::new(phi[3], phi[4], phi[5]);
    assert!((g - (w1.goal_enu_m() - o.gnss.pos_enu_m)).norm() < 1e-12);
    assert_eq!(
        phi[6..9],
        [
            o.obstacle.vel_enu_m_s.x,
            o.obstacle.vel_enu_m_s.y,
            o.obstacle.vel_enu_m_s.z
        ]
    );
}

#[test]
fn every_attack_is_deterministic_and_flags_its_onset() {
    use driftguard_sitl::gnss::AttackKind;
    let s = paper();
    let cmd = Command::Flow(FlowParams::nominal());
    for kind in AttackKind::ALL {
        let mut a = World::new(&s, Some(kind), 17).unwrap();
        let mut b = World::new(&s, Some(kind), 17).unwrap();
        for k in 1..=130u32 {
            let oa = a.step(&cmd).clone();
            assert_eq!(&oa, b.step(&cmd), "{kind} step {k}");
            assert_eq!(oa.attack_active, k >= 100, "{kind} step {k}");
        }
        assert_eq!(a.attack(), Some(kind));
    }
}

#[test]
fn source_set_two_navigates_on_fresh_external_nav_and_dead_reckons_when_it_stops() {
    let s = paper();
    let mut w = World::new(&s, None, 11).unwrap();
    for _ in 0..50 {
        w.step(&Command::Flow(FlowParams::nominal()));
    }
    // Kept but unused in source set 1.
    let t = w.observation().t_s;
    let far = Vector3::new(123.0, -45.0, 67.0);
    let v = Vector3::new(1.0, 2.0, 0.0);
    w.set_external_nav(ExternalNav {
        t_s: t,
        pos_enu_m: far,
        vel_enu_m_s: v,
    });
    let o = w.step(&Command::Flow(FlowParams::nominal())).clone();
    assert_eq!(o.estimator.aiding, Aiding::Gnss);
    assert!((o.estimator.pos_enu_m - far).norm() > 10.0);

    w.set_source(Source::Inertial);
    let dt = s.dt_s;
    let t = w.observation().t_s;
    w.set_external_nav(ExternalNav {
        t_s: t,
        pos_enu_m: far,
        vel_enu_m_s: v,
    });
    // One tick later the estimate is dt old: navigated on, carried by its velocity.
    let o = w.step(&Command::Velocity(Vector3::zeros())).clone();
    assert_eq!(o.estimator.aiding, Aiding::ExternalNav);
    assert!((o.estimator.pos_enu_m - (far + v * dt)).norm() < 1e-9);
    assert_eq!(o.estimator.vel_enu_m_s, v);
    // Not refreshed: stale after EXTNAV_FRESH_S, then dead reckoning from it.
    let fresh_ticks = (EXTNAV_FRESH_S / dt).floor() as usize;
    for _ in 1..fresh_ticks {
        let o = w.step(&Command::Velocity(Vector3::zeros())).clone();
        assert_eq!(o.estimator.aiding, Aiding::ExternalNav, "t {}", o.t_s);
    }
    let o = w.step(&Command::Velocity(Vector3::zeros())).clone();
    assert_eq!(o.estimator.aiding, Aiding::DeadReckoning);
    let carried = far + v * (dt * fresh_ticks as f64);
    assert!((o.estimator.pos_enu_m - carried).norm() < 5.0);
    // A non-finite estimate is ignored.
    w.set_external_nav(ExternalNav {
        t_s: f64::NAN,
        pos_enu_m: far,
        vel_enu_m_s: v,
    });
    let o = w.step(&Command::Velocity(Vector3::zeros())).clone();
    assert_eq!(o.estimator.aiding, Aiding::DeadReckoning);
}

#[test]
fn the_receivers_velocity_is_the_truths_and_a_drag_is_in_its_doppler() {
    let s = paper();
    let (mut err2, mut n, mut reported) = (0.0, 0.0, 0.0);
    for o in run(&s, 7, 150).iter().skip(1) {
        let v = o.gnss.velocity.expect("a fix carries a velocity");
        let e = v.vel_enu_m_s - o.truth.vel_enu_m_s;
        err2 += 0.5 * (e.x * e.x + e.y * e.y);
        reported += v.sigma_h_m_s;
        n += 1.0;
    }
    let (rms, sigma) = ((err2 / n).sqrt(), reported / n);
    assert!(
        rms < 2.0 * sigma && rms > 0.5 * sigma,
        "rms {rms}, reported σ {sigma}"
    );
    // A const-velocity drag: the Doppler carries the drag from the onset on.
    let mut drag = s.clone();
    drag.attack.velocity_enu_m_s = [1.0, 0.0, 0.0];
    drag.attack.onset_step = 50;
    let mut w = World::new(&drag, Some(AttackKind::ConstVelocity), 7).unwrap();
    let mut offset = Vec::new();
    for _ in 0..100 {
        let o = w.step(&Command::Flow(FlowParams::nominal()));
        if o.attack_active {
            offset.push(o.gnss.velocity.unwrap().vel_enu_m_s.x - o.truth.vel_enu_m_s.x);
        }
    }
    let mean = offset.iter().sum::<f64>() / offset.len() as f64;
    assert!((mean - 1.0).abs() < 0.05, "mean east offset {mean}");
    // With no Doppler noise configured, no velocity.
    let mut none = s.clone();
    none.gnss.doppler_sigma_m_s = 0.0;
    assert!(run(&none, 7, 5).iter().all(|o| o.gnss.velocity.is_none()));
}

#[test]
fn a_bad_doppler_sigma_is_refused_by_name() {
    for bad in ["-0.1", "11.0", "nan"] {
        let text = PAPER_TOML.replacen(
            "code_sigma_m = 1.0",
            &format!("code_sigma_m = 1.0\ndoppler_sigma_m_s = {bad}"),
            1,
        );
        let e = Scenario::from_toml_str(&text, "edited")
            .unwrap_err()
            .to_string();
        assert!(e.contains("gnss.doppler_sigma_m_s"), "{bad}: {e}");
    }
    let ok = edited(
        "code_sigma_m = 1.0",
        "code_sigma_m = 1.0\ndoppler_sigma_m_s = 0.05",
    );
    assert_eq!(ok.gnss.doppler_sigma_m_s, 0.05);
    assert_eq!(paper().gnss.doppler_sigma_m_s, 0.1, "the default");
}
