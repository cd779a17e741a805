//! End to end: the bundled SITL autopilot (`driftguard_sitl::autopilot::serve`) and the
//! monitor (the real tick, the shipped model) as two MAVLink endpoints over loopback
//! UDP on an ephemeral port (and over a pseudo-terminal pair for the serial test), in
//! lockstep, through `driftguard rehearse`'s library entry. Every episode is bounded
//! (`EPISODE_TIMEOUT`); nothing sleeps.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{PtyPair, TempDir};

use driftguard::cli::rehearse::{EpisodeResult, RehearseArgs, rehearse};
use driftguard::cli::replay::{ReplayArgs, replay_decisions};

fn args(attack: &str, response: &str) -> RehearseArgs {
    RehearseArgs {
        attack: attack.to_owned(),
        response: response.to_owned(),
        ..RehearseArgs::default()
    }
}

fn attacked(results: &[EpisodeResult]) -> &EpisodeResult {
    results.iter().find(|r| r.attack != "none").unwrap()
}

/// Rehearse the attacked episode only (`attacked_only` set on `a`) and return it.
fn rehearse_attacked(a: RehearseArgs) -> EpisodeResult {
    let results = rehearse(&RehearseArgs {
        attacked_only: true,
        ..a
    })
    .unwrap();
    attacked(&results).clone()
}

#[test]
fn nominal_flight_has_no_alarm_and_the_drift_run_is_deterministic_and_replayable() {
    let dir = TempDir::new("e2e-default");
    let a = RehearseArgs {
        decision_log_dir: Some(dir.path().to_path_buf()),
        ..RehearseArgs::default()
    };
    let results = rehearse(&a).unwrap();
    assert_eq!(results.len(), 2);
    let nominal = &results[0];
    assert_eq!(nominal.attack, "none");
    assert_eq!(nominal.alarm_s, None, "{nominal:?}");
    assert_eq!(nominal.response, None);
    assert_eq!(nominal.outcome, "goal", "{nominal:?}");
    assert_eq!(
        nominal.lockstep_timeouts, 0,
        "every tick came from the monitor"
    );
    assert!(nominal.ticks > 200, "{nominal:?}");
    let drift = &results[1];
    assert_eq!(drift.attack, "drift");
    assert_eq!(drift.onset_s, Some(20.0));
    assert!(drift.alarm_s.is_some(), "{drift:?}");
    assert_eq!(drift.lockstep_timeouts, 0);

    // The same seed again: the same decision logs, byte for byte.
    let dir2 = TempDir::new("e2e-default-again");
    let again = rehearse(&RehearseArgs {
        decision_log_dir: Some(dir2.path().to_path_buf()),
        ..RehearseArgs::default()
    })
    .unwrap();
    assert_eq!(again[0].steps, nominal.steps);
    for name in ["episode-1-nominal.jsonl", "episode-2-drift.jsonl"] {
        let first = std::fs::read(dir.join(name)).unwrap();
        assert!(first.len() > 10_000);
        assert_eq!(first, std::fs::read(dir2.join(name)).unwrap(), "{name}");
    }

    // Replaying the monitor's recording gives the live decision log, byte for byte.
    let out = dir.join("replayed.jsonl");
    let line = replay_decisions(
        &ReplayArgs {
            file: dir.join("episode-2-drift.tlog"),
            mode: Some("fly".to_owned()),
            decision_log_level: Some("tick".to_owned()),
            // The rehearsal flew the simulator's table; `replay` defaults to the
            // real-vehicle profile, so the SITL's recording is replayed with `sitl`.
            profile: Some("sitl".to_owned()),
            ..ReplayArgs::default()
        },
        &out,
    )
    .unwrap();
    assert!(line.contains("ticks"), "{line}");
    assert_eq!(
        std::fs::read(&out).unwrap(),
        std::fs::read(dir.join("episode-2-drift.jsonl")).unwrap()
    );
}

#[test]
fn alarm_switches_the_ekf_source_and_the_sitl_flies_inertial() {
    let r = rehearse_attacked(args("jump", "ekf-source"));
    let onset = r.onset_s.unwrap();
    let alarm = r.alarm_s.expect("the jump is detected");
    assert!(alarm >= onset && alarm <= onset + 5.0, "{r:?}");
    assert_eq!(r.response.as_deref(), Some("SET_EKF_SOURCE_SET(2)"));
    assert_eq!(r.response_outcome.as_deref(), Some("accepted"));
    assert!(r.response_acked_s.unwrap() >= r.response_sent_s.unwrap());
    assert_eq!(r.source, "inertial", "the SITL navigates on dead reckoning");
    assert!(r.offset_at_alarm_m.unwrap() > 10.0, "{r:?}");
    assert_ne!(r.outcome, "collision", "{r:?}");
}

#[test]
fn the_shipped_primary_catches_the_drift_and_the_fallback_is_acknowledged() {
    let results = rehearse(&RehearseArgs::default()).unwrap();
    assert_eq!(results[0].alarm_s, None, "no false alarm: {:?}", results[0]);
    let r = attacked(&results);
    let delay = r.delay_s.expect("the drift is detected");
    assert!((0.0..=5.0).contains(&delay), "{r:?}");
    // The default chain's first step, extnav, sends SET_EKF_SOURCE_SET(2) and rolls
    // the companion filter back; the autopilot ends on its ODOMETRY.
    assert!(
        r.response
            .as_deref()
            .unwrap()
            .starts_with("extnav, rollback"),
        "{r:?}"
    );
    assert_eq!(r.response_outcome.as_deref(), Some("accepted"), "{r:?}");
    assert_eq!(r.source, "extnav");
    assert_ne!(r.outcome, "collision", "{r:?}");
}

#[test]
fn the_config_file_selects_the_detectors() {
    let dir = TempDir::new("e2e-config");
    let config = dir.join("monitor.toml");
    // The paper's BOCPD on q as the primary: it misses this drift over MAVLink (as in
    // the in-process evaluation, docs/results), so the latch never closes ...
    std::fs::write(&config, "[detector]\nprimary = \"bocpd\"\n").unwrap();
    let paper = rehearse_attacked(RehearseArgs {
        config: Some(config.clone()),
        ..RehearseArgs::default()
    });
    assert_eq!(paper.alarm_s, None, "{paper:?}");
    // ... while τ = 20 instead of the paper's 10 lets it catch the drift, late.
    std::fs::write(&config, "[detector]\nprimary = \"bocpd\"\ntau = 20\n").unwrap();
    let r = rehearse_attacked(RehearseArgs {
        config: Some(config),
        ..RehearseArgs::default()
    });
    assert!(r.delay_s.unwrap() > 5.0, "{r:?}");
    assert_eq!(r.response_outcome.as_deref(), Some("accepted"), "{r:?}");
}

#[test]
fn mode_change_response_is_acknowledged() {
    let r = rehearse_attacked(args("jump", "mode:brake"));
    assert!(r.alarm_s.is_some(), "{r:?}");
    assert_eq!(r.response.as_deref(), Some("DO_SET_MODE(BRAKE)"));
    assert_eq!(r.response_outcome.as_deref(), Some("accepted"));
    assert_eq!(
        r.source, "gnss",
        "a mode change leaves the EKF source alone"
    );
}

#[test]
fn serial_link_over_a_pty_pair() {
    let Some(pty) = PtyPair::spawn() else {
        return;
    };
    let r = rehearse_attacked(RehearseArgs {
        sitl_connect: Some(format!("serial:{}:115200", pty.a)),
        monitor_connect: Some(format!("serial:{}:115200", pty.b)),
        ..args("jump", "ekf-source")
    });
    drop(pty);
    assert!(r.ticks > 100, "{r:?}");
    assert_eq!(r.response_outcome.as_deref(), Some("accepted"), "{r:?}");
    assert_eq!(r.source, "inertial");
}

#[test]
fn the_default_attacked_rehearsal_reaches_the_goal_with_the_rollback() {
    // Issue 14: the default chain's first step is `extnav`: on the latched alarm the
    // companion filter rolls back to before the onset, the SITL's source set 2
    // navigates on its ODOMETRY, and the default drift mission reaches the goal.
    let r = rehearse_attacked(RehearseArgs::default());
    assert_eq!(r.outcome, "goal", "{r:?}");
    assert!(r.alarm_s.is_some() && r.delay_s.unwrap() < 1.0, "{r:?}");
    let to = r.rollback_to_s.expect("rolled back");
    assert!(
        to <= r.onset_s.unwrap(),
        "rolled back to before the onset: {r:?}"
    );
    assert!(
        r.response.as_deref().unwrap().starts_with("extnav"),
        "{r:?}"
    );
    assert_eq!(r.response_outcome.as_deref(), Some("accepted"), "{r:?}");
    assert_eq!(
        r.source, "extnav",
        "the autopilot ends on the companion's estimate"
    );
    // Today's ekf-source on the same seed: dead reckoning from the dragged estimate.
    let old = rehearse_attacked(args("drift", "ekf-source"));
    assert_ne!(old.outcome, "goal", "{old:?}");
    assert_eq!(old.source, "inertial");
    assert_eq!(old.rollback_to_s, None);
}

#[test]
fn the_same_seeds_give_the_same_decisions_in_process_and_over_mavlink() {
    // Issue 14: `eval`'s in-process episode and `rehearse --seed` (the SITL and the
    // monitor over loopback UDP) with the default chain, seeds 1-4. Nominal: the same
    // outcome in the same number of steps. Drift: the same alarm tick, the same
    // rollback point, and the same outcome: the goal reached (in the same number of
    // steps) or not. How a lost mission ends differs by design: on `mode:land` the
    // in-process autopilot (no flight modes) holds until the step limit (`timeout`),
    // the SITL lands (`landed`). Measured on seeds 1-10 (this
    // test's code with `episodes: 10`, 2026-12-21): all 10 agree (all 10 reach the
    // goal since the filter's attitude-error states, 9 with the table of the velocity
    // average, 4 with the one before). Until the daemon
    // asked for the IMU streams before GPS_RAW_INT, 8 of 10 did (its filter started
    // two ticks after eval's; docs/measurements.md, "The test-seed looks").
    use driftguard::eval::episode::ShippedSetup;
    use driftguard::monitor::Policy;
    use driftguard_sitl::gnss::AttackKind;
    use driftguard_sitl::scenario::Scenario;

    let scenario = Scenario::paper().unwrap();
    let shipped = ShippedSetup::load().unwrap();
    let over_mavlink = rehearse(&RehearseArgs {
        seed: 1,
        episodes: 4,
        ..RehearseArgs::default()
    })
    .unwrap();
    assert_eq!(over_mavlink.len(), 8);
    let dt_s = scenario.dt_s;
    for r in &over_mavlink {
        let attack = (r.attack != "none").then_some(AttackKind::Drift);
        let policy = Policy::parse(driftguard::config::DEFAULT_RESPONSE).unwrap();
        let tr = shipped.fly(&scenario, policy, attack, r.seed).unwrap();
        let what = format!(
            "seed {} {}: in-process {tr:?}\nover MAVLink {r:?}",
            r.seed, r.attack
        );
        if attack.is_none() {
            assert_eq!(tr.outcome, r.outcome, "{what}");
            assert_eq!(tr.steps as u32, r.steps, "{what}");
            assert_eq!((tr.latch_step, r.alarm_s), (None, None), "{what}");
            continue;
        }
        let alarm_s = tr.latch_step.map(|k| k as f64 * dt_s);
        assert!(
            (alarm_s.unwrap() - r.alarm_s.unwrap()).abs() < 1e-6,
            "alarm: {what}"
        );
        let rolled = tr.rollback.unwrap().reached_us as f64 * 1e-6;
        assert!(
            (rolled - r.rollback_to_s.unwrap()).abs() < 1e-6,
            "rollback: {what}"
        );
        assert_eq!(tr.outcome == "goal", r.outcome == "goal", "outcome: {what}");
        if r.outcome == "goal" {
            assert_eq!(tr.steps as u32, r.steps, "steps to the goal: {what}");
        }
    }
}

#[test]
fn a_landing_is_landed_and_an_unsteered_hover_ends_as_planned() {
    // `mode:land` on the alarm: the vehicle touches down below the arena's floor,
    // which the world alone would call `left-arena` (led astray).
    let land = rehearse_attacked(args("drift", "mode:land"));
    assert_eq!(land.outcome, "landed", "{land:?}");
    assert!(
        driftguard::cli::rehearse::sentence(&land).contains("; landed"),
        "{land:?}"
    );
    // Watch mode: the monitor never steers, the autopilot holds its hover to the
    // step limit: the flight ended as planned, not "mission lost: out of time".
    let hover = rehearse(&RehearseArgs {
        mode: "watch".to_owned(),
        nominal_only: true,
        ..RehearseArgs::default()
    })
    .unwrap();
    assert_eq!(hover.len(), 1);
    assert_eq!(hover[0].outcome, "hover-end", "{:?}", hover[0]);
    let words = driftguard::cli::rehearse::sentence(&hover[0]);
    assert!(!words.contains("lost"), "{words}");
    // The source word is the one `serve` prints too.
    assert_eq!(hover[0].source, "gnss");
}

#[test]
fn on_px4_the_default_response_takes_gnss_out_of_ekf2_and_the_mission_is_saved() {
    // `rehearse --autopilot px4`: the SITL speaks PX4 (heartbeat, custom modes, EKF2
    // parameters, ODOMETRY fused only at ≥ 20 Hz). The default chain's `extnav` step
    // sets EKF2_GPS_CTRL = 0 (its PARAM_VALUE is the ack) and streams ODOMETRY at the
    // IMU rate; EKF2 navigates on it and the mission reaches the goal. No false alarm
    // on the nominal flight.
    let results = rehearse(&RehearseArgs {
        autopilot: driftguard_sitl::autopilot::AutopilotKind::Px4,
        ..RehearseArgs::default()
    })
    .unwrap();
    let nominal = results.iter().find(|r| r.attack == "none").unwrap();
    assert_eq!(nominal.alarm_s, None, "{nominal:?}");
    assert_eq!(nominal.outcome, "goal", "{nominal:?}");
    let drift = attacked(&results);
    let delay = drift.delay_s.unwrap();
    assert!((0.0..=1.0).contains(&delay), "{drift:?}");
    assert!(
        drift
            .response
            .as_deref()
            .is_some_and(|r| r.starts_with("extnav")),
        "{drift:?}"
    );
    assert_eq!(
        drift.response_outcome.as_deref(),
        Some("accepted"),
        "{drift:?}"
    );
    assert_eq!(drift.outcome, "goal", "{drift:?}");
    assert_eq!(
        drift.source, "extnav",
        "EKF2 fuses the companion's ODOMETRY"
    );
}
