//! The core's PX4 tests: a scripted brain's response steps against a synthetic PX4
//! autopilot (modes, EKF2_GPS_CTRL and its restore, readiness at connect).

use std::sync::Arc;

use super::*;
use crate::daemon::state::{PersistedParam, PersistedState, StateStore};
use crate::link::peer::SyntheticAutopilot;
use crate::link::vocab::{
    CommandResult, CopterMode, EKF2_GPS_CTRL, MAV_PARAM_TYPE_INT32, Outcome, Px4Mode,
};
use crate::monitor::decision_log::Shared;

/// The monitor's clock at `us` µs.
fn m(us: u64) -> MonitorUs {
    MonitorUs::from_us(us)
}

/// A brain that submits `script` at the first fix and records the outcomes.
#[derive(Debug, Default)]
struct Scripted {
    script: Vec<Command>,
    fired: bool,
    outcomes: Vec<(Command, Outcome)>,
    resumed: u32,
}

impl Brain for Scripted {
    fn describe(&self) -> String {
        "scripted".to_owned()
    }
    fn on_telemetry(&mut self, _now_us: MonitorUs, t: &Telemetry, out: &mut BrainOutput) {
        if matches!(t, Telemetry::GpsRaw(_)) && !self.fired {
            self.fired = true;
            out.commands.extend(self.script.iter().copied());
        }
    }
    fn on_command_outcome(&mut self, _now_us: MonitorUs, c: &Completion, _out: &mut BrainOutput) {
        self.outcomes.push((c.command, c.outcome));
    }
    fn on_link_state(&mut self, _now_us: MonitorUs, _state: LinkState) {}
    fn resume_gnss(&mut self, _now_us: MonitorUs) -> bool {
        self.resumed += 1;
        false
    }
    fn spoofing_state(&self) -> SpoofingState {
        SpoofingState::NotSpoofed
    }
    fn ticks(&self) -> u64 {
        u64::from(self.fired)
    }
}

const AP: SyntheticAutopilot = SyntheticAutopilot { system_id: 1 };
const EKF_SOURCE: Command = Command::SetEkfSourceSet { set: 2 };
const RESUME: Command = Command::SetEkfSourceSet { set: 1 };

/// A core for system 1 with `policy`, its brain submitting `script`, no inertial
/// streams; `store` as its state file.
fn px4_core(
    log: &Shared,
    policy: &str,
    script: &[Command],
    store: Option<Arc<StateStore>>,
) -> Core<Scripted> {
    let brain = Scripted {
        script: script.to_vec(),
        ..Scripted::default()
    };
    let c = test_core(brain, log, |cfg| {
        cfg.streams.imu_us = None;
        cfg.streams.attitude_us = None;
        cfg.streams.scaled_pressure_us = None;
        cfg.response_text = policy.to_owned();
    });
    match store {
        Some(s) => c.with_state_store(s),
        None => c,
    }
}

/// A PX4 heartbeat in POSCTL.
fn hb() -> crate::link::peer::Frame {
    AP.px4_heartbeat(Px4Mode::POSCTL.custom_mode())
}

fn fix(t: u64) -> crate::link::peer::Frame {
    AP.gps_fix_3d(t, 473_977_420, 85_455_940, 508_000)
}

/// `cmd`'s first COMMAND_LONG to the autopilot is among `out`'s frames.
fn sent(out: &Outbox, cmd: Command) -> bool {
    let mut w = Outbox::default();
    w.command_long(Target::autopilot(1), &cmd, 0);
    out.iter().any(|m| *m == w[0])
}

/// A state file of its own in the temp directory, with `params` in it.
fn store(name: &str, params: Vec<PersistedParam>) -> (std::path::PathBuf, Arc<StateStore>) {
    let dir = std::env::temp_dir().join(format!("dg-px4-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("state.json");
    let state = PersistedState {
        params,
        ..PersistedState::default()
    };
    crate::daemon::state::save(&path, &state).expect("state file written");
    let s = Arc::new(StateStore::open(&path).expect("state file read"));
    (path, s)
}

fn on_disk(path: &std::path::Path) -> Vec<PersistedParam> {
    crate::daemon::state::load(path)
        .expect("state file read")
        .params
}

#[test]
fn a_mode_step_goes_as_px4s_mode_and_its_heartbeat_confirms_it() {
    let log = Shared::default();
    let land = Command::SetMode(CopterMode::Land);
    let mut c = px4_core(&log, "mode:land", &[land], None);
    let mut out = Outbox::default();
    c.on_frame(m(0), &hb(), &mut out).expect("core");
    out.clear();
    c.on_frame(m(10), &fix(1_000_000), &mut out).expect("core");
    let px4_land = Command::SetPx4Mode(Px4Mode::AUTO_LAND);
    assert!(sent(&out, px4_land), "{out:?}");
    assert!(!sent(&out, land), "never ArduCopter's number to PX4");
    // param1 = custom mode enabled, param2 = AUTO (4), param3 = LAND (6).
    let mut w = Outbox::default();
    w.command_long(Target::autopilot(1), &px4_land, 0);
    let p = w.command_longs()[0].1;
    assert_eq!((p[0], p[1], p[2]), (1.0, 4.0, 6.0));
    c.on_frame(
        m(20),
        &AP.command_ack(&px4_land, CommandResult::Accepted),
        &mut out,
    )
    .expect("core");
    // The brain hears its own step's command.
    assert_eq!(c.brain().outcomes, [(land, Outcome::Accepted)]);
    assert!(!log.text().contains("mode_confirmed"));
    c.on_frame(
        m(30),
        &AP.px4_heartbeat(Px4Mode::AUTO_LAND.custom_mode()),
        &mut out,
    )
    .expect("core");
    assert!(
        log.text()
            .contains(r#"{"event":"mode_confirmed","t_us":1000000,"mode":"AUTO.LAND"}"#),
        "{}",
        log.text()
    );
}

#[test]
fn an_unconfirmed_px4_mode_is_said() {
    let log = Shared::default();
    let rtl = Command::SetMode(CopterMode::Rtl);
    let mut c = px4_core(&log, "mode:rtl", &[rtl], None);
    let mut out = Outbox::default();
    c.on_frame(m(0), &hb(), &mut out).expect("core");
    c.on_frame(m(10), &fix(1_000_000), &mut out).expect("core");
    let px4_rtl = Command::SetPx4Mode(Px4Mode::AUTO_RTL);
    c.on_frame(
        m(20),
        &AP.command_ack(&px4_rtl, CommandResult::Accepted),
        &mut out,
    )
    .expect("core");
    out.clear();
    // Still POSCTL after the deadline.
    c.on_frame(m(MODE_CONFIRM_US + 30), &hb(), &mut out)
        .expect("core");
    assert!(
        out.texts()
            .contains(&"driftguard: AUTO.RTL accepted, HEARTBEAT differs".to_owned()),
        "{:?}",
        out.texts()
    );
}

#[test]
fn a_mode_px4_cannot_fly_is_said_at_the_first_heartbeat_and_falls_through() {
    let log = Shared::default();
    let brake = Command::SetMode(CopterMode::Brake);
    let mut c = px4_core(&log, "mode:BRAKE,mode:LAND", &[brake], None);
    let mut out = Outbox::default();
    c.on_frame(m(0), &hb(), &mut out).expect("core");
    assert_eq!(out.texts(), ["driftguard: mode:BRAKE: no PX4 equivalent"]);
    assert!(
        log.text().contains(
            r#"{"event":"step_refused","t_us":0,"step":"mode:BRAKE","reason":"PX4 has no equivalent mode"}"#
        ),
        "{}",
        log.text()
    );
    out.clear();
    c.on_frame(m(10), &fix(1_000_000), &mut out).expect("core");
    // Not sent; the brain hears `unsupported` and escalates to its next step.
    assert!(out.command_longs().is_empty(), "{out:?}");
    assert_eq!(c.brain().outcomes, [(brake, Outcome::Unsupported)]);
    // The same policy on ArduPilot says nothing and sends BRAKE.
    let log = Shared::default();
    let mut c = px4_core(&log, "mode:BRAKE,mode:LAND", &[brake], None);
    let mut out = Outbox::default();
    c.on_frame(m(0), &AP.heartbeat(4), &mut out).expect("core");
    assert!(out.texts().is_empty());
    c.on_frame(m(10), &fix(1_000_000), &mut out).expect("core");
    assert!(sent(&out, brake));
}

#[test]
fn ekf_source_on_px4_reads_keeps_sets_and_confirms_ekf2_gps_ctrl() {
    let log = Shared::default();
    let (path, s) = store("fallback", Vec::new());
    let mut c = px4_core(&log, "ekf-source,mode:land", &[EKF_SOURCE], Some(s));
    let mut out = Outbox::default();
    c.on_frame(m(0), &hb(), &mut out).expect("core");
    out.clear();
    c.on_frame(m(10), &fix(1_000_000), &mut out).expect("core");
    assert!(!sent(&out, EKF_SOURCE), "no SET_EKF_SOURCE_SET to PX4");
    let asked: Vec<String> = out.param_requests().into_iter().map(|r| r.0).collect();
    assert_eq!(asked, [EKF2_GPS_CTRL]);
    out.clear();
    // PX4 answers bytewise: the value before, 7, is kept before the PARAM_SET goes.
    c.on_frame(m(20), &AP.px4_param_int(EKF2_GPS_CTRL, 7), &mut out)
        .expect("core");
    let kept = on_disk(&path);
    assert_eq!(kept.len(), 1);
    assert_eq!(
        (kept[0].original, kept[0].set_to, kept[0].restore_due),
        (7, 0, false)
    );
    assert_eq!(
        out.param_sets(),
        [(EKF2_GPS_CTRL.to_owned(), 0, MAV_PARAM_TYPE_INT32)]
    );
    // No answer for the ack timeout: sent again.
    out.clear();
    c.on_frame(m(1_000_030), &hb(), &mut out).expect("core");
    assert_eq!(out.param_sets().len(), 1, "resent after 1 s");
    c.on_frame(m(1_000_040), &AP.px4_param_int(EKF2_GPS_CTRL, 0), &mut out)
        .expect("core");
    assert_eq!(c.brain().outcomes, [(EKF_SOURCE, Outcome::Accepted)]);
    assert!(
        log.text().contains(
            r#""event":"param_outcome","t_us":1000000,"name":"EKF2_GPS_CTRL","purpose":"fallback","outcome":"accepted","value":0,"attempts":2"#
        ),
        "{}",
        log.text()
    );
    // The operator's clear command restores it (accepted even without a rollback).
    out.clear();
    let gcs = Target {
        system_id: 1,
        component_id: crate::link::vocab::COMPANION_COMPONENT_ID,
    };
    c.on_frame(
        m(2_000_000),
        &AP.routed_command(255, 190, gcs, &RESUME),
        &mut out,
    )
    .expect("core");
    assert_eq!(
        out.command_acks(),
        [(42_007, CommandResult::Accepted, 255, 190)]
    );
    assert_eq!(
        out.param_sets(),
        [(EKF2_GPS_CTRL.to_owned(), 7, MAV_PARAM_TYPE_INT32)],
        "7 bytewise"
    );
    assert!(on_disk(&path)[0].restore_due);
    c.on_frame(m(2_000_010), &AP.px4_param_int(EKF2_GPS_CTRL, 7), &mut out)
        .expect("core");
    assert!(on_disk(&path).is_empty(), "forgotten once confirmed");
    assert!(c.changed_param().is_none());
    assert!(
        out.texts()
            .contains(&"driftguard: EKF2_GPS_CTRL restored to 7".to_owned())
    );
}

#[test]
fn a_param_value_with_another_value_is_a_refusal_and_the_chain_escalates() {
    let log = Shared::default();
    let mut c = px4_core(&log, "ekf-source,mode:land", &[EKF_SOURCE], None);
    let mut out = Outbox::default();
    c.on_frame(m(0), &hb(), &mut out).expect("core");
    c.on_frame(m(10), &fix(1_000_000), &mut out).expect("core");
    c.on_frame(m(20), &AP.px4_param_int(EKF2_GPS_CTRL, 7), &mut out)
        .expect("core");
    c.on_frame(m(30), &AP.px4_param_int(EKF2_GPS_CTRL, 7), &mut out)
        .expect("core");
    assert_eq!(c.brain().outcomes, [(EKF_SOURCE, Outcome::Denied)]);
    assert!(
        c.changed_param().is_none(),
        "nothing changed, nothing to restore"
    );
}

#[test]
fn every_attempt_unanswered_is_timed_out_and_the_record_stays() {
    let log = Shared::default();
    let mut c = px4_core(&log, "ekf-source", &[EKF_SOURCE], None);
    let mut out = Outbox::default();
    c.on_frame(m(0), &hb(), &mut out).expect("core");
    c.on_frame(m(10), &fix(1_000_000), &mut out).expect("core");
    c.on_frame(m(20), &AP.px4_param_int(EKF2_GPS_CTRL, 7), &mut out)
        .expect("core");
    let mut sets = 0;
    for s in 1..=10u64 {
        out.clear();
        c.on_frame(m(s * 1_000_000 + 20), &hb(), &mut out)
            .expect("core");
        sets += out.param_sets().len();
    }
    assert_eq!(sets, 7, "8 transmissions in all");
    assert_eq!(c.brain().outcomes, [(EKF_SOURCE, Outcome::TimedOut)]);
    assert_eq!(c.changed_param().map(|p| p.original), Some(7));
}

#[test]
fn after_a_restart_a_due_restore_goes_at_connect_and_is_said_every_minute_until_confirmed() {
    // `--clear-alarm` marked it due while the monitor was stopped.
    let due = PersistedParam {
        name: EKF2_GPS_CTRL.to_owned(),
        original: 7,
        set_to: 0,
        param_type: MAV_PARAM_TYPE_INT32,
        restore_due: true,
    };
    let log = Shared::default();
    let (path, s) = store("restart", vec![due]);
    let mut c = px4_core(&log, "ekf-source", &[], Some(s));
    let mut out = Outbox::default();
    c.on_frame(m(0), &hb(), &mut out).expect("core");
    assert_eq!(
        out.param_sets(),
        [(EKF2_GPS_CTRL.to_owned(), 7, MAV_PARAM_TYPE_INT32)]
    );
    // Unanswered: after its attempts it is said, then again each minute, each
    // time with a new round of PARAM_SETs.
    let mut said = Vec::new();
    let mut sets = 0;
    let mut now = 0;
    while now < 130_000_000 {
        now += 1_000_000;
        out.clear();
        c.on_frame(m(now), &hb(), &mut out).expect("core");
        sets += out.param_sets().len();
        if out
            .texts()
            .contains(&"driftguard: EKF2_GPS_CTRL=7 restore unconfirmed".to_owned())
        {
            said.push(now);
        }
    }
    assert_eq!(said.len(), 3, "{said:?}");
    assert!(
        said.windows(2).all(|w| w[1] - w[0] == RESTORE_REMINDER_US),
        "{said:?}"
    );
    assert!(sets > 8, "asked again: {sets}");
    assert_eq!(on_disk(&path).len(), 1, "kept until confirmed");
    c.on_frame(m(now + 10), &AP.px4_param_int(EKF2_GPS_CTRL, 7), &mut out)
        .expect("core");
    assert!(on_disk(&path).is_empty());
    out.clear();
    c.on_frame(m(now + RESTORE_REMINDER_US * 2), &hb(), &mut out)
        .expect("core");
    assert!(
        !out.texts().concat().contains("EKF2_GPS_CTRL"),
        "{:?}",
        out.texts()
    );
    assert!(out.param_sets().is_empty());
}

#[test]
fn after_a_restart_with_the_alarm_still_latched_the_value_before_is_kept() {
    // The monitor restarted between the fallback and the clear: the record says 7.
    let held = PersistedParam {
        name: EKF2_GPS_CTRL.to_owned(),
        original: 7,
        set_to: 0,
        param_type: MAV_PARAM_TYPE_INT32,
        restore_due: false,
    };
    let log = Shared::default();
    let (path, s) = store("latched", vec![held]);
    let mut c = px4_core(&log, "ekf-source", &[EKF_SOURCE], Some(s));
    let mut out = Outbox::default();
    c.on_frame(m(0), &hb(), &mut out).expect("core");
    assert!(
        out.param_sets().is_empty(),
        "nothing restored before the clear"
    );
    // The restored response sends its step again: no read (PX4 says 0 now), 0 set.
    out.clear();
    c.on_frame(m(10), &fix(1_000_000), &mut out).expect("core");
    assert!(out.param_requests().is_empty());
    assert_eq!(
        out.param_sets(),
        [(EKF2_GPS_CTRL.to_owned(), 0, MAV_PARAM_TYPE_INT32)]
    );
    c.on_frame(m(20), &AP.px4_param_int(EKF2_GPS_CTRL, 0), &mut out)
        .expect("core");
    assert_eq!(on_disk(&path)[0].original, 7, "the value before, not 0");
}

#[test]
fn ardupilot_gets_set_ekf_source_set_and_no_parameter() {
    let log = Shared::default();
    let mut c = px4_core(&log, "ekf-source", &[EKF_SOURCE], None);
    let mut out = Outbox::default();
    c.on_frame(m(0), &AP.heartbeat(4), &mut out).expect("core");
    out.clear();
    c.on_frame(m(10), &fix(1_000_000), &mut out).expect("core");
    assert!(sent(&out, EKF_SOURCE));
    assert!(out.param_sets().is_empty() && out.param_requests().is_empty());
}

#[test]
fn readiness_at_connect_uses_px4s_table_and_bytewise_values() {
    let log = Shared::default();
    let policy = crate::monitor::Policy::parse("extnav").expect("policy");
    let mut c = test_core(Scripted::default(), &log, |cfg| {
        cfg.streams.imu_us = None;
        cfg.streams.attitude_us = None;
        cfg.streams.scaled_pressure_us = None;
        cfg.readiness = Some(policy);
    });
    let mut out = Outbox::default();
    c.on_frame(m(0), &hb(), &mut out).expect("core");
    let asked: Vec<String> = out.param_requests().into_iter().map(|r| r.0).collect();
    assert_eq!(
        asked,
        [
            "EKF2_GPS_CTRL",
            "EKF2_EV_CTRL",
            "EKF2_HGT_REF",
            "EKF2_EV_DELAY",
            "MAV_ODOM_LP"
        ]
    );
    out.clear();
    for (name, v) in [
        ("EKF2_GPS_CTRL", 7),
        ("EKF2_EV_CTRL", 0),
        ("EKF2_HGT_REF", 0),
        ("MAV_ODOM_LP", 0),
    ] {
        c.on_frame(m(10), &AP.px4_param_int(name, v), &mut out)
            .expect("core");
    }
    c.on_frame(m(10), &AP.px4_param_float("EKF2_EV_DELAY", 20.0), &mut out)
        .expect("core");
    assert_eq!(
        out.texts().concat(),
        "driftguard: extnav not ready: EKF2_EV_CTRL = 0 (Horizontal position not fused), needs bit 0 (Horizontal position) set"
    );
}

/// A brain that streams an ExternalNav estimate at every fix: 2 m/s north from the
/// origin, 10 m up.
#[derive(Debug, Default)]
struct Streaming {
    ticks: u64,
}

impl Brain for Streaming {
    fn describe(&self) -> String {
        "streaming".to_owned()
    }
    fn on_telemetry(&mut self, _now_us: MonitorUs, t: &Telemetry, out: &mut BrainOutput) {
        if let Telemetry::GpsRaw(f) = t {
            self.ticks += 1;
            let t_s = f.time_us.as_secs_f64();
            out.extnav = Some(crate::monitor::ExtNavEstimate {
                t_us: f.time_us.as_us(),
                pos_enu_m: [0.0, 2.0 * t_s, 10.0],
                vel_enu_m_s: [0.0, 2.0, 0.0],
                pos_sigma_m: [1.0; 3],
                vel_sigma_m_s: [0.1; 3],
            });
        }
    }
    fn on_command_outcome(&mut self, _now_us: MonitorUs, _c: &Completion, _out: &mut BrainOutput) {}
    fn on_link_state(&mut self, _now_us: MonitorUs, _state: LinkState) {}
    fn spoofing_state(&self) -> SpoofingState {
        SpoofingState::Detected
    }
    fn ticks(&self) -> u64 {
        self.ticks
    }
}

/// Two seconds of a hovering vehicle (IMU and ATTITUDE every 20 ms, 5 ms after a fix
/// every 200 ms, a HEARTBEAT each second) with `heartbeat`; the ODOMETRYs of the
/// second second, sorted by time.
fn odometry_of(
    heartbeat: impl Fn() -> crate::link::peer::Frame,
) -> Vec<(u64, [f32; 3], u8, u8, u8)> {
    let log = Shared::default();
    let mut c = test_core(Streaming::default(), &log, |_| {});
    let mut out = Outbox::default();
    c.on_frame(m(0), &heartbeat(), &mut out).expect("core");
    c.on_frame(
        m(1),
        &AP.home_position(473_977_420, 85_455_940, 508_000),
        &mut out,
    )
    .expect("core");
    let mut odometry = Vec::new();
    for k in 1..=100u64 {
        let now = k * 20_000;
        out.clear();
        if now % 1_000_000 == 0 {
            c.on_frame(m(now), &heartbeat(), &mut out).expect("core");
        }
        if now % 200_000 == 0 {
            c.on_frame(m(now), &fix(1_000_000 + now), &mut out)
                .expect("core");
        }
        let at = now + 5_000;
        c.on_frame(m(at), &AP.attitude((at / 1_000) as u32, [0.0; 3]), &mut out)
            .expect("core");
        c.on_frame(m(at), &AP.highres_imu(at, [0.0, 0.0, -9.806_65]), &mut out)
            .expect("core");
        if now > 1_000_000 {
            odometry.extend(out.odometries());
        }
    }
    odometry.sort_by_key(|o| o.0);
    odometry
}

#[test]
fn px4_gets_odometry_at_50_hz_in_its_frames_propagated_between_ticks() {
    let odo = odometry_of(hb);
    // One second: every IMU sample sends one (the ticks' own included).
    assert!((45..=55).contains(&odo.len()), "{} in 1 s", odo.len());
    // PX4's frames: MAV_FRAME_LOCAL_NED (1) for pose and velocity, one stream.
    assert!(odo.iter().all(|o| (o.2, o.3) == (1, 1)), "{odo:?}");
    assert!(odo.iter().all(|o| o.4 == odo[0].4));
    // Never more than 1/30 s apart; the estimate moves north at its 2 m/s.
    for w in odo.windows(2) {
        let dt_s = (w[1].0 - w[0].0) as f64 * 1e-6;
        assert!(dt_s > 0.0 && dt_s <= 1.0 / 30.0, "{w:?}");
        let vn = f64::from(w[1].1[0] - w[0].1[0]) / dt_s;
        assert!((vn - 2.0).abs() < 0.05, "{vn} m/s: {w:?}");
        assert!((w[1].1[2] + 10.0).abs() < 1e-3, "down −10 m: {w:?}");
    }
}

#[test]
fn ardupilot_gets_odometry_at_the_tick_only() {
    let odo = odometry_of(|| AP.heartbeat(4));
    assert_eq!(odo.len(), 5, "{odo:?}");
    assert!(odo.iter().all(|o| o.2 != 1), "ArduPilot's LOCAL_FRD label");
}

#[test]
fn a_clear_while_the_fallback_is_in_flight_restores_after_its_outcome() {
    let log = Shared::default();
    let mut c = px4_core(&log, "ekf-source", &[EKF_SOURCE], None);
    let mut out = Outbox::default();
    c.on_frame(m(0), &hb(), &mut out).expect("core");
    c.on_frame(m(10), &fix(1_000_000), &mut out).expect("core");
    c.on_frame(m(20), &AP.px4_param_int(EKF2_GPS_CTRL, 7), &mut out)
        .expect("core");
    let gcs = Target {
        system_id: 1,
        component_id: crate::link::vocab::COMPANION_COMPONENT_ID,
    };
    out.clear();
    c.on_frame(m(30), &AP.routed_command(255, 190, gcs, &RESUME), &mut out)
        .expect("core");
    assert!(
        out.param_sets().is_empty(),
        "the fallback's set finishes first"
    );
    c.on_frame(m(40), &AP.px4_param_int(EKF2_GPS_CTRL, 0), &mut out)
        .expect("core");
    assert_eq!(c.brain().outcomes, [(EKF_SOURCE, Outcome::Accepted)]);
    assert_eq!(
        out.param_sets(),
        [(EKF2_GPS_CTRL.to_owned(), 7, MAV_PARAM_TYPE_INT32)]
    );
}
