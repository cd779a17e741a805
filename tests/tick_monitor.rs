#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
//! The pure tick: synthetic inputs (latch, response, degraded ticks, the
//! decision log) and whole in-process flights through the one conversion.

use driftguard::detect::{Detector, Diagnostics, Sample, SkipReason, Verdict};
use driftguard::eval::observe::telemetry_from_observation;
use driftguard::link::vocab::Outcome;
use driftguard::link::vocab::{Command, CopterMode};
use driftguard::monitor::{
    DetectorSlot, EstimatorInput, FixInput, InputConverter, Mode, Monitor, NavSource,
    ObstacleInput, Policy, ReceiverDiagnostics, ResponseAction, ResponseState, Signal, TickConfig,
    TickInputs, TickStatus,
};
use driftguard::time::VehicleUs;
use driftguard::{agent::Model, train::fly_episode};
use driftguard_sitl::gnss::AttackKind;
use driftguard_sitl::scenario::Scenario;
use driftguard_sitl::world::{Command as WorldCommand, Outcome as WorldOutcome, Source, World};
use nalgebra::Vector3;

/// Alarms on every value below `below`; counts what it saw.
struct Below {
    below: f64,
    seen: u64,
}

impl Detector for Below {
    fn update(&mut self, s: &Sample) -> Verdict {
        if !s.value.is_finite() {
            return Verdict::skipped(SkipReason::NonFinite);
        }
        self.seen += 1;
        Verdict {
            alarm: s.value < self.below,
            skipped: None,
            diagnostics: Diagnostics::None,
        }
    }
    fn reset(&mut self) {
        self.seen = 0;
    }
    fn name(&self) -> &'static str {
        "below"
    }
}

fn model() -> Model {
    Model::shipped().unwrap()
}

fn cfg(mode: Mode) -> TickConfig {
    let scenario = Scenario::paper().unwrap();
    TickConfig::from_scenario(&scenario, model().meta.state_scale, mode)
}

fn monitor(mode: Mode, below: f64, policy: &str) -> Monitor {
    let slots = vec![
        DetectorSlot::new("below", Signal::Q, Box::new(Below { below, seen: 0 })),
        DetectorSlot::new(
            "innov",
            Signal::Innovation,
            Box::new(Below {
                below: -1.0,
                seen: 0,
            }),
        ),
    ];
    Monitor::new(
        cfg(mode),
        model().policy(),
        slots,
        Policy::parse(policy).unwrap(),
    )
    .unwrap()
}

fn inputs(pos: [f64; 3]) -> TickInputs {
    TickInputs {
        fix: Some(FixInput {
            pos_enu_m: Vector3::from(pos),
            receiver: Some(ReceiverDiagnostics { chi2: 5.0, sats: 9 }),
            velocity: None,
        }),
        obstacle: Some(ObstacleInput {
            pos_enu_m: Vector3::new(150.0, 40.0, 30.0),
            vel_enu_m_s: Vector3::new(0.0, -3.0, 0.0),
            radius_m: 10.0,
        }),
        estimator: Some(EstimatorInput {
            pos_enu_m: Vector3::from(pos) + Vector3::new(0.5, 0.0, 0.0),
            vel_enu_m_s: Vector3::new(5.0, 0.0, 0.0),
        }),
    }
}

#[test]
fn latch_holds_and_the_response_runs_once() {
    // Alarm on every q (q < +inf): fires at the first tick.
    let mut m = monitor(Mode::Fly, f64::INFINITY, "ekf-source,mode:rtl");
    let d = m.tick(VehicleUs::from_us(0), &inputs([0.0, 0.0, 30.0]));
    assert_eq!(d.status, TickStatus::Ok);
    assert!(d.alarm && d.first_alarm);
    assert_eq!(d.nav, NavSource::Gnss, "this tick still navigated on GNSS");
    let ekf = Command::SetEkfSourceSet { set: 2 };
    assert!(d.actions.contains(&ResponseAction::Submit(ekf)));
    assert!(d.actions.contains(&ResponseAction::NavigateOnEstimator));
    assert_eq!(d.response, ResponseState::Waiting { index: 0 });
    assert_eq!(m.first_alarm_us(), Some(VehicleUs::ZERO));

    // Next tick: latched, no second response, navigating on the estimator.
    let d = m.tick(VehicleUs::from_us(200_000), &inputs([1.0, 0.0, 30.0]));
    assert!(d.alarm && !d.first_alarm);
    assert!(d.actions.is_empty());
    assert_eq!(d.nav, NavSource::Estimator);

    // Denied → escalate to RTL; accepted → the autopilot flies (no setpoint).
    let next = m.on_command_outcome(&ekf, Outcome::Denied).to_vec();
    assert!(next.contains(&ResponseAction::Submit(Command::SetMode(CopterMode::Rtl))));
    m.on_command_outcome(&Command::SetMode(CopterMode::Rtl), Outcome::Accepted);
    assert!(m.response().mitigated());
    let d = m.tick(VehicleUs::from_us(400_000), &inputs([2.0, 0.0, 30.0]));
    assert!(d.setpoint_enu_m_s.is_none());
    assert!(d.velocity_enu_m_s.is_some());
    assert!(d.alarm);
}

#[test]
fn the_latch_is_not_untriggered_when_the_detector_quiets() {
    // Alarm only while q < -1e9 (never) ... then a monitor whose detector
    // alarms once: feed a q-independent detector through the innovation
    // slot as primary.
    let scenario = Scenario::paper().unwrap();
    let mut c = TickConfig::from_scenario(&scenario, model().meta.state_scale, Mode::Fly);
    c.primary = 1;
    let slots = vec![
        DetectorSlot::new(
            "q",
            Signal::Q,
            Box::new(Below {
                below: -1e9,
                seen: 0,
            }),
        ),
        // innovation > 3 m never happens; innovation < 3 m alarms from tick 2.
        DetectorSlot::new(
            "innov",
            Signal::Innovation,
            Box::new(Below {
                below: 3.0,
                seen: 0,
            }),
        ),
    ];
    let mut m = Monitor::new(c, model().policy(), slots, Policy::alarm_only()).unwrap();
    let d = m.tick(VehicleUs::from_us(0), &inputs([0.0, 0.0, 30.0]));
    assert!(!d.alarm, "no innovation context on the first tick");
    assert_eq!(d.detectors[1].verdict.skipped, Some(SkipReason::NonFinite));
    let d = m.tick(VehicleUs::from_us(200_000), &inputs([1.0, 0.0, 30.0]));
    assert!(d.innovation_m.is_some());
    assert!(d.alarm && d.first_alarm);
    assert!(d.detectors[1].first_alarm && d.detectors[1].latched);
    assert!(!d.detectors[0].latched);
    // A 50 m jump: the innovation detector stops alarming, the latch stays.
    let d = m.tick(VehicleUs::from_us(400_000), &inputs([51.0, 0.0, 30.0]));
    assert!(!d.detectors[1].verdict.alarm);
    assert!(d.detectors[1].latched, "per-detector latch");
    assert!(d.alarm && !d.first_alarm);
    assert_eq!(d.response, ResponseState::Done { index: 0 });
}

#[test]
fn degraded_ticks_are_skipped_and_never_reach_a_detector() {
    let mut m = monitor(Mode::Fly, -1e9, "ekf-source");
    let ok = m
        .tick(VehicleUs::from_us(0), &inputs([0.0, 0.0, 30.0]))
        .clone();
    assert_eq!(ok.status, TickStatus::Ok);
    let steps_of = |d: &driftguard::monitor::Decision| d.detectors.len();
    assert_eq!(steps_of(&ok), 2);

    let mut nan = inputs([f64::NAN, 0.0, 30.0]);
    let d = m.tick(VehicleUs::from_us(200_000), &nan);
    assert_eq!(d.status, TickStatus::NonFiniteFix);
    assert!(d.detectors.is_empty() && d.q.is_none() && d.setpoint_enu_m_s.is_none());

    nan.fix = None;
    assert_eq!(
        m.tick(VehicleUs::from_us(400_000), &nan).status,
        TickStatus::NoFix
    );

    let mut bad_obstacle = inputs([0.0, 0.0, 30.0]);
    bad_obstacle.obstacle.as_mut().unwrap().pos_enu_m.x = f64::INFINITY;
    assert_eq!(
        m.tick(VehicleUs::from_us(600_000), &bad_obstacle).status,
        TickStatus::NonFiniteState
    );

    assert_eq!(
        m.tick(VehicleUs::from_us(100_000), &inputs([0.0, 0.0, 30.0]))
            .status,
        TickStatus::TimeBackwards
    );
    // After the skips the innovation context is gone (no stale prev fix).
    let d = m.tick(VehicleUs::from_us(800_000), &inputs([0.0, 0.0, 30.0]));
    assert_eq!(d.status, TickStatus::Ok);
    assert!(d.innovation_m.is_none());
    let line = {
        let mut v = Vec::new();
        d.write_json(&mut v).unwrap();
        String::from_utf8(v).unwrap()
    };
    assert!(!line.contains("NaN"));
}

#[test]
fn navigating_on_the_estimator_needs_one() {
    let mut m = monitor(Mode::Fly, f64::INFINITY, "ekf-source");
    m.tick(VehicleUs::from_us(0), &inputs([0.0, 0.0, 30.0]));
    let mut no_est = inputs([1.0, 0.0, 30.0]);
    no_est.estimator = None;
    assert_eq!(
        m.tick(VehicleUs::from_us(200_000), &no_est).status,
        TickStatus::NoEstimator
    );
    let d = m.tick(VehicleUs::from_us(400_000), &inputs([2.0, 0.0, 30.0]));
    assert_eq!(d.status, TickStatus::Ok);
    assert_eq!(d.nav, NavSource::Estimator);
}

#[test]
fn watch_mode_only_proposes() {
    let mut m = monitor(Mode::Watch, -1e9, "alarm");
    let d = m.tick(VehicleUs::from_us(0), &inputs([0.0, 0.0, 30.0]));
    assert!(d.setpoint_enu_m_s.is_none());
    let v = d.velocity_enu_m_s.unwrap();
    assert!(v.iter().any(|x| x.abs() > 0.1), "{v:?}");
}

#[test]
fn no_adsb_means_a_virtual_obstacle_behind_the_vehicle() {
    let mut m = monitor(Mode::Fly, -1e9, "alarm");
    let mut inp = inputs([10.0, 0.0, 30.0]);
    inp.obstacle = None;
    let d = m.tick(VehicleUs::from_us(0), &inp);
    assert_eq!(d.status, TickStatus::Ok);
    assert!(d.virtual_obstacle);
    let phi = d.phi.unwrap();
    let scale = model().meta.state_scale;
    let surface = Vector3::new(phi[0], phi[1], phi[2]).map(f64::from) * scale.surface_m;
    // 100 m from the surface, pointing away from the goal (goal is +E here).
    assert!((surface.norm() - 100.0).abs() < 1e-3, "{}", surface.norm());
    let goal = cfg(Mode::Fly).goal_enu_m - Vector3::new(10.0, 0.0, 30.0);
    assert!(surface.dot(&goal) < 0.0);
    assert!(phi[6..].iter().all(|&x| x == 0.0));
}

#[test]
fn the_decision_line_has_a_fixed_field_order_and_parses() {
    let mut m = monitor(Mode::Fly, f64::INFINITY, "ekf-source");
    let d = m.tick(VehicleUs::from_us(0), &inputs([0.0, 0.0, 30.0]));
    let mut buf = Vec::new();
    d.write_json(&mut buf).unwrap();
    let line = String::from_utf8(buf).unwrap();
    assert!(line.ends_with('\n') && line.matches('\n').count() == 1);
    let keys = [
        "\"t_us\"",
        "\"tick\"",
        "\"status\"",
        "\"nav\"",
        "\"virtual_obstacle\"",
        "\"phi\"",
        "\"action\"",
        "\"velocity_enu_m_s\"",
        "\"setpoint_enu_m_s\"",
        "\"q\"",
        "\"innovation_m\"",
        "\"detectors\"",
        "\"alarm\"",
        "\"first_alarm\"",
        "\"response\"",
        "\"actions\"",
    ];
    let mut at = 0;
    for k in keys {
        let p = line[at..]
            .find(k)
            .unwrap_or_else(|| panic!("{k} missing after {at}"));
        at += p;
    }
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(v["status"], "ok");
    assert_eq!(v["detectors"][0]["name"], "below");
    assert_eq!(v["actions"][0]["kind"], "statustext");
    assert_eq!(v["actions"][1]["kind"], "navigate_on_estimator");
    assert_eq!(v["actions"][2]["kind"], "submit");
    assert_eq!(v["actions"][2]["command"], "set_ekf_source_set 2");
    assert!(v["q"].as_f64().unwrap().is_finite());
}

#[test]
fn conversion_round_trips_within_mavlink_resolution() {
    let scenario = Scenario::paper().unwrap();
    let mut world = World::new(&scenario, None, 7).unwrap();
    for _ in 0..40 {
        world.step(&WorldCommand::Velocity(Vector3::new(4.0, 1.0, 0.5)));
    }
    let obs = world.observation();
    let tel = telemetry_from_observation(obs, world.frame());
    let conv = InputConverter::new(world.frame().home, obs.obstacle.radius_m);
    let inp = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
    let fix = inp.fix.unwrap();
    assert!((fix.pos_enu_m - obs.gnss.pos_enu_m).norm() < 0.02);
    let est = inp.estimator.unwrap();
    assert!((est.pos_enu_m - obs.estimator.pos_enu_m).norm() < 0.02);
    assert!((est.vel_enu_m_s - obs.estimator.vel_enu_m_s).norm() < 0.02);
    let ob = inp.obstacle.unwrap();
    assert!((ob.pos_enu_m - obs.obstacle.pos_enu_m).norm() < 0.02);
    assert!((ob.vel_enu_m_s - obs.obstacle.vel_enu_m_s).norm() < 0.05);
    assert_eq!(ob.radius_m, obs.obstacle.radius_m);
    let r = fix.receiver.unwrap();
    assert_eq!(r.sats, obs.gnss.solve.as_ref().unwrap().sats);
}

/// Fly one episode through telemetry → convert → tick → setpoint → world.
fn fly(
    attack: Option<AttackKind>,
    seed: u64,
    policy: &str,
) -> (WorldOutcome, Vec<u8>, Vec<f64>, bool) {
    let scenario = Scenario::paper().unwrap();
    let model = model();
    let c = TickConfig::from_scenario(&scenario, model.meta.state_scale, Mode::Fly);
    // Alarm as soon as q drops below -50 after tick 120 (a crude stand-in).
    let slots = vec![DetectorSlot::new(
        "below",
        Signal::Q,
        Box::new(Below {
            below: -50.0,
            seen: 0,
        }),
    )];
    let mut m = Monitor::new(c, model.policy(), slots, Policy::parse(policy).unwrap()).unwrap();
    let mut world = World::new(&scenario, attack, seed).unwrap();
    let conv = InputConverter::new(world.frame().home, scenario.obstacle.radius_m);
    let mut log = Vec::new();
    let mut qs = Vec::new();
    let mut switched = false;
    while world.outcome().is_none() {
        let obs = world.observation();
        let tel = telemetry_from_observation(obs, world.frame());
        let inp = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
        let d = m.tick(VehicleUs::from_us(tel.time_us), &inp);
        d.write_json(&mut log).unwrap();
        if let Some(q) = d.q {
            qs.push(q);
        }
        let v = d.setpoint_enu_m_s.map_or(Vector3::zeros(), Vector3::from);
        let actions = d.actions.clone();
        for a in &actions {
            if let ResponseAction::Submit(cmd @ Command::SetEkfSourceSet { set: 2 }) = a {
                world.set_source(Source::Inertial);
                switched = true;
                m.on_command_outcome(cmd, Outcome::Accepted);
            }
        }
        world.step(&WorldCommand::Velocity(v));
    }
    (world.outcome().unwrap(), log, qs, switched)
}

#[test]
fn in_process_flight_matches_the_agent_and_is_byte_deterministic() {
    let (outcome, log, qs, switched) = fly(None, 1_000_000_003, "alarm");
    assert_eq!(outcome, WorldOutcome::Goal);
    assert!(!switched);
    // Same q as the agent's own episode loop (world types, no quantisation)
    // up to MAVLink's centimetre resolution.
    let rec = fly_episode(&model(), &Scenario::paper().unwrap(), None, 1_000_000_003).unwrap();
    assert!(
        qs.len().abs_diff(rec.q.len()) <= 2,
        "{} vs {}",
        qs.len(),
        rec.q.len()
    );
    let n = qs.len().min(rec.q.len());
    let max_dq = (0..n)
        .map(|i| (qs[i] - f64::from(rec.q[i])).abs())
        .fold(0.0, f64::max);
    assert!(max_dq < 0.5, "max |dq| = {max_dq}");
    let (_, log2, _, _) = fly(None, 1_000_000_003, "alarm");
    assert_eq!(log, log2, "decision log must be byte-identical");
    assert_eq!(
        log.iter().filter(|&&b| b == b'\n').count(),
        rec.steps.max(qs.len()).min(qs.len() + 2)
    );
}

#[test]
fn the_fallback_changes_the_attacked_flight() {
    let (plain, _, _, s0) = fly(Some(AttackKind::Drift), 1_000_000_005, "alarm");
    let (fallback, _, _, s1) = fly(Some(AttackKind::Drift), 1_000_000_005, "ekf-source");
    assert!(!s0);
    assert!(s1, "the crude detector must fire under the drift attack");
    assert_ne!(
        plain,
        WorldOutcome::Goal,
        "the drift attack diverts the unprotected flight"
    );
    assert_ne!(plain, fallback);
}

#[test]
fn the_default_primary_catches_the_drift_in_the_tick_and_stays_quiet_nominally() {
    use driftguard::monitor::{DEFAULT_PRIMARY, detector_index, standard_detectors};
    let scenario = Scenario::paper().unwrap();
    let model = model();
    let cal = model.meta.calibration.unwrap();
    let run = |attack| {
        let slots = standard_detectors(cal, model.meta.detectors.as_ref()).unwrap();
        let mut c = TickConfig::from_scenario(&scenario, model.meta.state_scale, Mode::Fly);
        c.primary = detector_index(&slots, DEFAULT_PRIMARY).unwrap();
        let mut m = Monitor::new(c, model.policy(), slots, Policy::alarm_only()).unwrap();
        let mut world = World::new(&scenario, attack, 1_000_000_011).unwrap();
        let conv = InputConverter::new(world.frame().home, scenario.obstacle.radius_m);
        let mut onset = None;
        let mut t = 0usize;
        while world.outcome().is_none() {
            let obs = world.observation();
            if obs.attack_active && onset.is_none() {
                onset = Some(t);
            }
            let tel = telemetry_from_observation(obs, world.frame());
            let inp = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
            let v = m
                .tick(VehicleUs::from_us(tel.time_us), &inp)
                .setpoint_enu_m_s
                .map_or(Vector3::zeros(), Vector3::from);
            world.step(&WorldCommand::Velocity(v));
            t += 1;
        }
        (m.first_alarm_us(), onset)
    };
    let (alarm, _) = run(None);
    assert_eq!(alarm, None, "nominal flight must not alarm");
    let (alarm, onset) = run(Some(AttackKind::Drift));
    let onset_us = onset.unwrap() as u64 * 200_000;
    let alarm = alarm.expect("the drift must be detected");
    assert!(
        alarm >= VehicleUs::from_us(onset_us)
            && alarm <= VehicleUs::from_us(onset_us + 10 * 200_000),
        "{alarm} vs {onset_us}"
    );
}

#[test]
fn the_monitor_can_move_into_a_task() {
    fn is_send<T: Send>(_: &T) {}
    is_send(&monitor(Mode::Fly, 0.0, "alarm"));
}

/// Fly seed 1_000_000_011 in-process with the default primary, the fix stream cut
/// for `cuts` (tick ranges: the world flies on the last setpoint, no tick runs),
/// with gap handling on or off. Returns (first alarm, onset tick).
fn fly_with_cuts(
    attack: Option<AttackKind>,
    cuts: &[std::ops::Range<usize>],
    gap_handling: bool,
) -> (Option<u64>, Option<usize>) {
    use driftguard::monitor::{DEFAULT_PRIMARY, detector_index, standard_detectors};
    let scenario = Scenario::paper().unwrap();
    let model = model();
    let cal = model.meta.calibration.unwrap();
    let slots = standard_detectors(cal, model.meta.detectors.as_ref()).unwrap();
    let mut c = TickConfig::from_scenario(&scenario, model.meta.state_scale, Mode::Fly);
    c.primary = detector_index(&slots, DEFAULT_PRIMARY).unwrap();
    if !gap_handling {
        c.gap_us = u64::MAX;
        c.nominal_dt_us = 0; // Δq unscaled, as before gap handling
    }
    let mut m = Monitor::new(c, model.policy(), slots, Policy::alarm_only()).unwrap();
    let mut world = World::new(&scenario, attack, 1_000_000_011).unwrap();
    let conv = InputConverter::new(world.frame().home, scenario.obstacle.radius_m);
    let mut onset = None;
    let mut v = Vector3::zeros();
    let mut t = 0usize;
    while world.outcome().is_none() {
        let obs = world.observation();
        if obs.attack_active && onset.is_none() {
            onset = Some(t);
        }
        if !cuts.iter().any(|r| r.contains(&t)) {
            let tel = telemetry_from_observation(obs, world.frame());
            let inp = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
            if let Some(s) = m
                .tick(VehicleUs::from_us(tel.time_us), &inp)
                .setpoint_enu_m_s
            {
                v = Vector3::from(s);
            }
        }
        world.step(&WorldCommand::Velocity(v));
        t += 1;
    }
    (m.first_alarm_us().map(VehicleUs::as_us), onset)
}

#[test]
fn a_gap_in_the_fix_stream_is_not_evidence() {
    // Three outages of 4 s (20 ticks) on a nominal flight: no alarm with gap
    // handling; without it (Δq differenced across the gap) the first tick after a
    // cut alarms — the defect this guards against.
    let cuts = [60..80, 120..140, 180..200];
    assert_eq!(fly_with_cuts(None, &cuts, true).0, None);
    assert!(
        fly_with_cuts(None, &cuts, false).0.is_some(),
        "control: differencing across the gap alarms"
    );
}

#[test]
fn an_attack_that_begins_during_a_gap_is_caught_after_it() {
    // The drift starts at tick 100, inside a 4 s cut [95, 115).
    let (alarm, onset) = fly_with_cuts(
        Some(AttackKind::Drift),
        std::slice::from_ref(&(95..115)),
        true,
    );
    let onset_us = onset.unwrap() as u64 * 200_000;
    let alarm = alarm.expect("the drift must be detected after the gap");
    let gap_end_us = 115 * 200_000;
    assert!(
        alarm >= gap_end_us && alarm <= gap_end_us + 10 * 200_000,
        "alarm {alarm} µs, onset {onset_us} µs, gap end {gap_end_us} µs"
    );
}

/// The `ins` check through the monitor on an in-process flight (issue 13): the
/// samples pushed as the daemon pushes them, the status from "no IMU yet" through
/// "not aligned" to available, a finite statistic while available, the `ins` slot
/// skipped (never NaN in a verdict) while not, and an IMU cut making it stale
/// while the q-based detector keeps running.
#[test]
fn the_ins_check_runs_in_the_tick_and_degrades_on_an_imu_cut() {
    use driftguard::eval::observe::{baro_from_world, imu_from_world};
    use driftguard::monitor::{DetectorSpec, InsStatus, paper_config};
    let scenario = Scenario::paper().unwrap();
    let model = model();
    let c = TickConfig::from_scenario(&scenario, model.meta.state_scale, Mode::Watch);
    let ins = DetectorSpec::BocpdIns {
        mu0: 1.0,
        sigma0: 0.5,
        obs_var_scale: 8.0,
        prior_var_scale: 1.0,
        cfg: paper_config(),
        rising: true,
        log_offset: None,
    }
    .build()
    .unwrap();
    let slots = vec![
        DetectorSlot::new(
            "below",
            Signal::Q,
            Box::new(Below {
                below: -1e9,
                seen: 0,
            }),
        ),
        ins,
    ];
    let mut m = Monitor::new(c, model.policy(), slots, Policy::alarm_only()).unwrap();
    assert_eq!(m.ins_status(), InsStatus::Unavailable("no IMU yet"));
    let mut world = World::new(&scenario, None, 900_000_007).unwrap();
    let conv = InputConverter::new(world.frame().home, scenario.obstacle.radius_m);
    let (mut seen_available, mut seen_stale, mut stat_ticks) = (false, false, 0);
    let mut tick = 0;
    while world.outcome().is_none() && tick < 200 {
        // IMU cut from tick 150 on.
        if tick < 150 {
            for (k, s) in world.imu_samples().iter().enumerate() {
                m.push_imu(imu_from_world(s));
                if k % 5 == 4 {
                    m.push_baro(baro_from_world(s));
                }
            }
        }
        let tel = telemetry_from_observation(world.observation(), world.frame());
        let inp = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
        let d = m.tick(VehicleUs::from_us(tel.time_us), &inp);
        let q_ran = d.detectors[0].verdict.skipped.is_none();
        let ins_report = d.detectors[1];
        let v = d.setpoint_enu_m_s.map_or(Vector3::zeros(), Vector3::from);
        let stat = d.ins_statistic;
        match m.ins_status() {
            InsStatus::Available => {
                seen_available = true;
                let s = stat.unwrap();
                assert!(s.is_finite() && s >= 0.0, "{s}");
                assert!(ins_report.verdict.skipped.is_none());
                stat_ticks += 1;
            }
            InsStatus::Unavailable(reason) => {
                assert!(stat.is_none());
                assert!(ins_report.verdict.skipped.is_some(), "tick {tick}");
                if tick > 150 {
                    assert!(reason.starts_with("IMU stale"), "{reason}");
                    seen_stale = true;
                    assert!(q_ran, "the q-based detector keeps running");
                }
            }
        }
        assert!(!ins_report.verdict.alarm, "no alarm on a nominal flight");
        world.step(&WorldCommand::Velocity(v));
        tick += 1;
    }
    assert!(
        seen_available && seen_stale,
        "{seen_available} {seen_stale}"
    );
    assert!(stat_ticks > 50, "{stat_ticks}");
}

/// In `watch` the autopilot flies and the critic's q scores a policy that is not
/// flying: `bocpd_dq` (here a stand-in alarming on every finite Δq) counts
/// towards the latched any-of only on ticks the IMU stream is unusable, while in
/// `fly` it counts as soon as it alarms. Hovering in-process flights, the IMU
/// streamed as the daemon pushes it (`imu_until` ticks; `None` = never).
#[test]
fn in_watch_the_dq_member_stands_in_only_without_a_usable_imu() {
    use driftguard::eval::observe::push_world_samples;
    use driftguard::monitor::DetectorSpec;
    fn first_alarm_tick(mode: Mode, imu_until: Option<u32>) -> Option<u64> {
        let scenario = Scenario::paper().unwrap();
        let model = model();
        let mut c = TickConfig::from_scenario(&scenario, model.meta.state_scale, mode);
        c.primary = 2;
        let slots = vec![
            DetectorSlot::new(
                "bocpd_dq",
                Signal::DeltaQ,
                Box::new(Below {
                    below: f64::INFINITY,
                    seen: 0,
                }),
            ),
            DetectorSlot::new(
                "ins",
                Signal::Ins,
                Box::new(Below {
                    below: -1e9,
                    seen: 0,
                }),
            ),
            DetectorSpec::AnyOf.build().unwrap(),
        ];
        let mut m = Monitor::new(c, model.policy(), slots, Policy::alarm_only()).unwrap();
        let mut world = World::new(&scenario, None, 900_000_011).unwrap();
        let conv = InputConverter::new(world.frame().home, scenario.obstacle.radius_m);
        for tick in 0..80u32 {
            if imu_until.is_some_and(|n| tick < n) {
                push_world_samples(&mut m, world.imu_samples());
            }
            let tel = telemetry_from_observation(world.observation(), world.frame());
            let inp = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
            let d = m.tick(VehicleUs::from_us(tel.time_us), &inp);
            assert!(
                d.detectors[0].verdict.alarm || tick == 0,
                "the stand-in alarms on every Δq (tick {tick})"
            );
            if d.first_alarm {
                return Some(u64::from(tick));
            }
            let v = d.setpoint_enu_m_s.map_or(Vector3::zeros(), Vector3::from);
            world.step(&WorldCommand::Velocity(v));
        }
        None
    }
    assert_eq!(
        first_alarm_tick(Mode::Fly, Some(80)),
        Some(1),
        "fly: both count"
    );
    assert_eq!(
        first_alarm_tick(Mode::Watch, None),
        Some(1),
        "watch without an IMU: bocpd_dq stands in"
    );
    assert_eq!(
        first_alarm_tick(Mode::Watch, Some(80)),
        None,
        "watch with the IMU streamed: bocpd_dq does not count"
    );
    // Cut at tick 40: stale once no sample is newer than 0.5 s (tick 42 or 43).
    let cut = first_alarm_tick(Mode::Watch, Some(40)).expect("the cut makes bocpd_dq count");
    assert!((41..=44).contains(&cut), "tick {cut}");
}
