//! The core's unit tests: scripted brains driven through frames of a synthetic
//! autopilot.

use super::*;
use crate::link::peer::SyntheticAutopilot;
use crate::link::vocab::CommandResult;
use crate::monitor::decision_log::Shared;
use crate::time::MonitorUs;

/// The monitor's clock at `us`.
fn m(us: u64) -> MonitorUs {
    MonitorUs::from_us(us)
}

/// A brain that counts what it is given.
#[derive(Debug, Default)]
struct Counting {
    telemetry: u64,
    link: Vec<LinkState>,
    fix_times_us: Vec<u64>,
}

impl Brain for Counting {
    fn describe(&self) -> String {
        "counting".to_owned()
    }
    fn on_telemetry(&mut self, _now_us: MonitorUs, t: &Telemetry, _out: &mut BrainOutput) {
        self.telemetry += 1;
        if let Telemetry::GpsRaw(f) = t {
            self.fix_times_us.push(f.time_us.as_us());
        }
    }
    fn on_command_outcome(&mut self, _now_us: MonitorUs, _c: &Completion, _out: &mut BrainOutput) {}
    fn on_link_state(&mut self, _now_us: MonitorUs, state: LinkState) {
        self.link.push(state);
    }
    fn spoofing_state(&self) -> SpoofingState {
        SpoofingState::NotSpoofed
    }
    fn ticks(&self) -> u64 {
        0
    }
}

/// A core around [`Counting`] for the first autopilot heard, asking for
/// GLOBAL_POSITION_INT too and not for SCALED_PRESSURE.
fn core(log: &Shared) -> Core<Counting> {
    test_core(Counting::default(), log, |cfg| {
        cfg.target = TargetSystem::FirstAutopilot;
        cfg.streams.global_position_int_us = Some(200_000);
        cfg.streams.scaled_pressure_us = None;
    })
}

#[test]
fn silent_before_the_vehicle_is_heard_then_asks_for_its_streams() {
    let log = Shared::default();
    let mut c = core(&log);
    let mut out = Outbox::default();
    c.on_timer(m(0), &mut out).expect("the core call succeeds");
    assert!(
        out.is_empty(),
        "nothing is sent before the vehicle is known"
    );
    let ap = SyntheticAutopilot { system_id: 7 };
    c.on_frame(m(10), &ap.heartbeat(4), &mut out)
        .expect("the core call succeeds");
    assert_eq!(c.system_id(), Some(7));
    assert_eq!(c.link_state(), LinkState::Connected);
    assert!(
        log.text()
            .contains(r#""event":"connected","t_us":0,"system_id":7"#)
    );
    // One SET_MESSAGE_INTERVAL and one REQUEST_MESSAGE in flight at once.
    let mut want = Outbox::default();
    want.command_long(
        Target::autopilot(7),
        &Stream::GlobalPositionInt.at_interval(200_000),
        0,
    );
    want.command_long(
        Target::autopilot(7),
        &Stream::HomePosition.request_once(),
        0,
    );
    assert_eq!(out, want);
    assert_eq!(c.brain().link, [LinkState::Connected]);
}

#[test]
fn a_heartbeat_timeout_is_link_lost_and_reported() {
    let log = Shared::default();
    let mut c = core(&log);
    let mut out = Outbox::default();
    let ap = SyntheticAutopilot { system_id: 1 };
    c.on_frame(m(0), &ap.heartbeat(4), &mut out)
        .expect("the core call succeeds");
    out.clear();
    c.on_timer(m(4_000_000), &mut out)
        .expect("the core call succeeds");
    assert_eq!(c.link_state(), LinkState::Lost);
    assert!(
        log.text().contains(r#""event":"link_lost""#),
        "{}",
        log.text()
    );
    let mut want = Outbox::default();
    want.heartbeat();
    assert!(
        want.statustext(
            Severity::Warning,
            "driftguard: link lost, detectors paused",
            1
        )
        .is_ok()
    );
    // The unanswered stream requests are not resent into a lost link (they go
    // again when it returns).
    want.gnss_integrity(0, SpoofingState::Unknown);
    assert_eq!(
        out, want,
        "our heartbeat, the warning, then integrity unknown"
    );
    assert_eq!(c.brain().link, [LinkState::Connected, LinkState::Lost]);
}

#[test]
fn other_systems_are_counted_not_served() {
    let log = Shared::default();
    let mut c = core(&log);
    let mut out = Outbox::default();
    let ap = SyntheticAutopilot { system_id: 1 };
    let stranger = SyntheticAutopilot { system_id: 42 };
    c.on_frame(m(0), &ap.heartbeat(4), &mut out)
        .expect("the core call succeeds");
    let before = c.brain().telemetry;
    c.on_frame(m(1), &stranger.home_position(1, 2, 3), &mut out)
        .expect("the core call succeeds");
    assert_eq!(c.stats().other_system, 1);
    assert_eq!(c.brain().telemetry, before);
}

#[test]
fn one_poisoned_stamp_is_dropped_alone() {
    // Defect: one GPS_RAW_INT with time_usec 0 or 2^64-1 made every later tick
    // `time_backwards`; now it is dropped and the stream ticks on.
    let log = Shared::default();
    let mut c = core(&log);
    let mut out = Outbox::default();
    let ap = SyntheticAutopilot { system_id: 1 };
    c.on_frame(m(0), &ap.heartbeat(4), &mut out)
        .expect("the core call succeeds");
    let fix = |t| ap.gps_fix_3d(t, 473_977_420, 85_455_940, 508_000);
    let mut now = 0;
    for (i, stamp) in [1_000_000, 1_200_000, 0, 1_400_000, u64::MAX, 1_600_000]
        .into_iter()
        .enumerate()
    {
        now = 1_000 * i as u64;
        c.on_frame(m(now), &fix(stamp), &mut out)
            .expect("the core call succeeds");
    }
    assert_eq!(
        c.brain().fix_times_us,
        [1_000_000, 1_200_000, 1_400_000, 1_600_000]
    );
    assert_eq!(c.stats().implausible_stamps, 2);
    c.on_timer(m(now), &mut out)
        .expect("the core call succeeds");
    c.finish().expect("the core call succeeds");
    assert!(
        log.text().contains(r#""event":"shutdown","t_us":1600000"#),
        "{}",
        log.text()
    );
}

#[test]
fn an_autopilot_reboot_resyncs_and_time_runs_on() {
    let log = Shared::default();
    let mut c = core(&log);
    let mut out = Outbox::default();
    let ap = SyntheticAutopilot { system_id: 1 };
    c.on_frame(m(0), &ap.heartbeat(4), &mut out)
        .expect("the core call succeeds");
    let fix = |t| ap.gps_fix_3d(t, 473_977_420, 85_455_940, 508_000);
    let mut now = 0;
    for k in 0..10 {
        now = k * 200_000;
        c.on_frame(m(now), &fix(100_000_000 + k * 200_000), &mut out)
            .expect("the core call succeeds");
    }
    // Reboot: boot time restarts at 1 s.
    for k in 0..5 {
        now += 200_000;
        c.on_frame(m(now), &ap.heartbeat(4), &mut out)
            .expect("the core call succeeds");
        c.on_frame(m(now), &fix(1_000_000 + k * 200_000), &mut out)
            .expect("the core call succeeds");
    }
    let t = &c.brain().fix_times_us;
    assert_eq!(t.len(), 10 + 3, "two stamps rejected, then the re-sync");
    assert!(t.windows(2).all(|w| w[1] == w[0] + 200_000), "{t:?}");
    assert_eq!(c.stats().time_resyncs, 1);
    assert!(
        log.text().contains(r#""event":"time_resync""#),
        "{}",
        log.text()
    );
}

/// `cmd` is among the COMMAND_LONGs queued in `out` (first transmission).
fn asked(out: &Outbox, cmd: Command) -> bool {
    let mut w = Outbox::default();
    w.command_long(Target::autopilot(1), &cmd, 0);
    out.iter().any(|m| *m == w[0])
}

/// A brain that ticks on every fix.
#[derive(Debug, Default)]
struct Ticking {
    ticks: u64,
}

impl Brain for Ticking {
    fn describe(&self) -> String {
        "ticking".to_owned()
    }
    fn on_telemetry(&mut self, _now_us: MonitorUs, t: &Telemetry, _out: &mut BrainOutput) {
        if matches!(t, Telemetry::GpsRaw(_)) {
            self.ticks += 1;
        }
    }
    fn on_command_outcome(&mut self, _now_us: MonitorUs, _c: &Completion, _out: &mut BrainOutput) {}
    fn on_link_state(&mut self, _now_us: MonitorUs, _state: LinkState) {}
    fn spoofing_state(&self) -> SpoofingState {
        SpoofingState::NotSpoofed
    }
    fn ticks(&self) -> u64 {
        self.ticks
    }
}

#[test]
fn inertial_streams_are_asked_for_before_the_tick_clock_and_again_after_a_link_loss() {
    use crate::link::vocab::CommandResult::Accepted;
    let log = Shared::default();
    let mut c = test_core(Ticking::default(), &log, |_| {});
    let ap = SyntheticAutopilot { system_id: 1 };
    let gps = Stream::GpsRawInt.at_interval(200_000);
    let hi = Stream::HighresImu.at_interval(20_000);
    let att = Stream::Attitude.at_interval(20_000);
    let baro = Stream::ScaledPressure.at_interval(20_000);
    let mut out = Outbox::default();
    c.on_frame(m(0), &ap.heartbeat(4), &mut out)
        .expect("the core call succeeds");
    assert!(asked(&out, hi) && asked(&out, Stream::HomePosition.request_once()));
    assert!(
        !asked(&out, gps),
        "the inertial streams first: one SET_MESSAGE_INTERVAL at a time"
    );
    c.on_frame(
        m(1),
        &ap.command_ack(&Stream::HomePosition.request_once(), Accepted),
        &mut out,
    )
    .expect("the core call succeeds");
    // Each ack lets the next SET_MESSAGE_INTERVAL go: ATTITUDE,
    // SCALED_PRESSURE, then GPS_RAW_INT (the tick's clock) last.
    let mut now = 0;
    for (answered, next) in [(hi, att), (att, baro), (baro, gps)] {
        now += 10_000;
        out.clear();
        c.on_frame(m(now), &ap.command_ack(&answered, Accepted), &mut out)
            .expect("the core call succeeds");
        assert!(asked(&out, next), "{next:?} after {answered:?}");
    }
    now += 10_000;
    c.on_frame(m(now), &ap.command_ack(&gps, Accepted), &mut out)
        .expect("the core call succeeds");
    // Link lost, then back: everything is asked for again, the IMU included.
    c.on_timer(m(4_000_000), &mut out)
        .expect("the core call succeeds");
    assert_eq!(c.link_state(), LinkState::Lost);
    out.clear();
    c.on_frame(m(5_000_000), &ap.heartbeat(4), &mut out)
        .expect("the core call succeeds");
    assert!(
        asked(&out, hi),
        "re-requested after the link loss: {out:?} {}",
        log.text()
    );
    for (answered, next) in [(hi, att), (att, baro), (baro, gps)] {
        out.clear();
        c.on_frame(m(5_010_000), &ap.command_ack(&answered, Accepted), &mut out)
            .expect("the core call succeeds");
        assert!(
            asked(&out, next),
            "{next:?} after {answered:?}, after the link loss"
        );
    }
}

#[test]
fn a_stream_request_whose_ack_is_lost_is_answered_by_its_data() {
    use crate::link::vocab::CommandResult::Accepted;
    let log = Shared::default();
    let mut c = test_core(Ticking::default(), &log, |_| {});
    let ap = SyntheticAutopilot { system_id: 1 };
    let hi = Stream::HighresImu.at_interval(20_000);
    let att = Stream::Attitude.at_interval(20_000);
    let mut out = Outbox::default();
    c.on_frame(m(0), &ap.heartbeat(4), &mut out)
        .expect("the core call succeeds");
    assert!(asked(&out, hi));
    // Its ack is lost, its data comes: the next request goes now, not after the
    // ack timeout, and the log says how it was answered.
    out.clear();
    c.on_frame(
        m(20_000),
        &ap.highres_imu(20_000, [0.0, 0.0, -9.8]),
        &mut out,
    )
    .expect("the core call succeeds");
    assert!(asked(&out, att), "{out:?} {}", log.text());
    assert!(
        log.text().contains(
            r#""command":"SET_MESSAGE_INTERVAL(105, 20000 us)","outcome":"streaming","attempts":1"#
        ),
        "{}",
        log.text()
    );
    // Acked first (the usual order), the data answers nothing more.
    out.clear();
    c.on_frame(m(30_000), &ap.command_ack(&att, Accepted), &mut out)
        .expect("the core call succeeds");
    c.on_frame(m(40_000), &ap.attitude(40, [0.0, 0.0, 0.0]), &mut out)
        .expect("the core call succeeds");
    assert_eq!(log.text().matches(r#""outcome":"streaming""#).count(), 1);
    assert!(
        log.text()
            .contains(r#""command":"SET_MESSAGE_INTERVAL(30, 20000 us)","outcome":"accepted""#),
        "{}",
        log.text()
    );
}

#[test]
fn inertial_streams_are_asked_for_again_after_an_autopilot_reboot() {
    use crate::link::vocab::CommandResult::Accepted;
    let log = Shared::default();
    let mut c = test_core(Ticking::default(), &log, |_| {});
    let ap = SyntheticAutopilot { system_id: 1 };
    let gps = Stream::GpsRawInt.at_interval(200_000);
    let hi = Stream::HighresImu.at_interval(20_000);
    let mut out = Outbox::default();
    c.on_frame(m(0), &ap.heartbeat(4), &mut out)
        .expect("the core call succeeds");
    let home = Stream::HomePosition.request_once();
    let mut now = 0;
    for cmd in [
        home,
        hi,
        Stream::Attitude.at_interval(20_000),
        Stream::ScaledPressure.at_interval(20_000),
        gps,
    ] {
        now += 1_000;
        c.on_frame(m(now), &ap.command_ack(&cmd, Accepted), &mut out)
            .expect("the core call succeeds");
    }
    c.on_frame(m(now), &ap.home_position(1, 2, 3), &mut out)
        .expect("the core call succeeds");
    let fix = |t| ap.gps_fix_3d(t, 473_977_420, 85_455_940, 508_000);
    for k in 0..10 {
        now = 10_000 + k * 200_000;
        c.on_frame(m(now), &fix(100_000_000 + k * 200_000), &mut out)
            .expect("the core call succeeds");
    }
    // Reboot: boot time restarts at 1 s; the third consistent stamp re-syncs.
    out.clear();
    for k in 0..3 {
        now += 200_000;
        c.on_frame(m(now), &ap.heartbeat(4), &mut out)
            .expect("the core call succeeds");
        c.on_frame(m(now), &fix(1_000_000 + k * 200_000), &mut out)
            .expect("the core call succeeds");
    }
    assert_eq!(c.stats().time_resyncs, 1);
    assert!(asked(&out, hi), "the IMU asked again after the reboot");
    for cmd in [
        hi,
        Stream::Attitude.at_interval(20_000),
        Stream::ScaledPressure.at_interval(20_000),
    ] {
        out.clear();
        c.on_frame(m(now + 1_000), &ap.command_ack(&cmd, Accepted), &mut out)
            .expect("the core call succeeds");
    }
    assert!(asked(&out, gps), "and then GPS_RAW_INT");
}

#[test]
fn refused_or_silent_inertial_streams_never_stop_the_ticks() {
    use crate::link::vocab::CommandResult::{Accepted, Denied, Unsupported};
    let log = Shared::default();
    let mut c = test_core(Ticking::default(), &log, |_| {});
    let ap = SyntheticAutopilot { system_id: 1 };
    let mut out = Outbox::default();
    c.on_frame(m(0), &ap.heartbeat(4), &mut out)
        .expect("the core call succeeds");
    let gps = Stream::GpsRawInt.at_interval(200_000);
    let answers = [
        (Stream::HighresImu.at_interval(20_000), Unsupported),
        (Stream::Attitude.at_interval(20_000), Accepted),
        (Stream::ScaledPressure.at_interval(20_000), Denied),
        (gps, Accepted),
        (Stream::ScaledImu.at_interval(20_000), Unsupported),
        (Stream::RawImu.at_interval(20_000), Unsupported),
    ];
    let mut now = 0;
    for (cmd, result) in answers {
        now += 10_000;
        assert!(asked(&out, cmd), "{cmd:?} asked");
        out.clear();
        c.on_frame(m(now), &ap.command_ack(&cmd, result), &mut out)
            .expect("the core call succeeds");
    }
    c.on_frame(m(now), &ap.home_position(1, 2, 3), &mut out)
        .expect("the core call succeeds");
    let mut integrity_unknown = 0;
    for k in 0..100u64 {
        now = 100_000 + k * 200_000;
        out.clear();
        c.on_frame(
            m(now),
            &ap.gps_fix_3d(1_000_000 + k * 200_000, 1, 2, 3),
            &mut out,
        )
        .expect("the core call succeeds");
        if k % 5 == 0 {
            c.on_frame(m(now), &ap.heartbeat(4), &mut out)
                .expect("the core call succeeds");
            c.on_timer(m(now), &mut out)
                .expect("the core call succeeds");
            let mut want = Outbox::default();
            want.gnss_integrity(0, SpoofingState::Unknown);
            integrity_unknown += usize::from(out.iter().any(|m| *m == want[0]));
        }
        // ATTITUDE was accepted but never comes; nothing asks for it again.
        assert!(!asked(&out, Stream::Attitude.at_interval(20_000)));
    }
    assert_eq!(c.brain().ticks(), 100);
    assert_eq!(integrity_unknown, 0, "never UNKNOWN for want of the IMU");
    let text = log.text();
    assert!(!text.contains("not_monitoring"), "{text}");
    assert!(
        text.contains(r#""command":"SET_MESSAGE_INTERVAL(105, 20000 us)","outcome":"unsupported""#),
        "{text}"
    );
}

/// A 20 s hover fed through the core: the samples reach the monitor, whose
/// `ins` check is unavailable while its filter aligns and then available.
#[test]
fn samples_reach_the_monitor_and_ins_unavailable_is_logged_once() {
    // Fixes: enough of them for the check to align (its filter 6 s, a shadow
    // then old enough to compare).
    const FIXES: u64 = 100;
    let cfg = crate::daemon::BrainConfig {
        mode: crate::monitor::Mode::Watch,
        model_dir: None,
        goal_enu_m: None,
        obstacle_radius_m: 10.0,
        detector: crate::monitor::DetectorOverrides::default(),
        response: crate::monitor::Policy::alarm_only(),
        profile: None,
    };
    let brain = crate::daemon::TickBrain::from_config(&cfg)
        .unwrap_or_else(|e| unreachable!("{e}"))
        .with_home_from_first_fix(true);
    let log = Shared::default();
    let mut c = test_core(brain, &log, |cfg| cfg.passive = true);
    let ap = SyntheticAutopilot { system_id: 1 };
    let mut out = Outbox::default();
    c.on_frame(m(0), &ap.heartbeat(4), &mut out)
        .expect("the core call succeeds");
    let mut names = Vec::new();
    let mut texts = Vec::new();
    // Per fix: whether its tick sent an `ins` value.
    let mut ins_ticks = Vec::new();
    for k in 1..=FIXES {
        let fix_us = 1_000_000 + k * 200_000;
        for j in 0..10u64 {
            let t_us = fix_us - 180_000 + j * 20_000;
            let now = t_us - 1_000_000;
            c.on_frame(m(now), &ap.highres_imu(t_us, [0.0, 0.0, -9.81]), &mut out)
                .expect("the core call succeeds");
            c.on_frame(
                m(now),
                &ap.attitude((t_us / 1_000) as u32, [0.0, 0.0, 1.0]),
                &mut out,
            )
            .expect("the core call succeeds");
            c.on_frame(
                m(now),
                &ap.scaled_pressure((t_us / 1_000) as u32, 1_000.0),
                &mut out,
            )
            .expect("the core call succeeds");
        }
        // A stray IMU stamp is dropped by the IMU's own clock, never the fixes'.
        c.on_frame(
            m(fix_us - 1_000_000),
            &ap.highres_imu(u64::MAX, [0.0; 3]),
            &mut out,
        )
        .expect("the core call succeeds");
        out.clear();
        if k % 5 == 0 {
            c.on_frame(m(fix_us - 1_000_000), &ap.heartbeat(4), &mut out)
                .expect("the core call succeeds");
        }
        c.on_frame(
            m(fix_us - 1_000_000),
            &ap.gps_fix_3d(fix_us, 473_977_420, 85_455_940, 508_000),
            &mut out,
        )
        .expect("the core call succeeds");
        let tick_names: Vec<String> = out.named_values().into_iter().map(|(n, _)| n).collect();
        ins_ticks.push(tick_names.iter().any(|n| n == "ins"));
        names.extend(tick_names);
        texts.extend(out.texts());
    }
    assert_eq!(c.brain().ticks(), FIXES);
    assert_eq!(c.stats().sample_stamps_dropped, FIXES);
    let s = c.brain().inertial_stats();
    // The decoder reports the step back from 2^64-1 once: the good sample after
    // each stray stamp goes with it (one per fix after the first).
    assert_eq!(
        (s.imu_pushed, s.baro_pushed, s.imu_unpaired),
        (10 * FIXES - (FIXES - 1), 10 * FIXES, 0)
    );
    assert!(names.iter().any(|n| n == "q") && names.iter().any(|n| n == "tick"));
    // Unavailable while aligning, said once however many ticks that lasts; then
    // available, said once, and from then on every tick carries the statistic.
    let text = log.text();
    assert_eq!(
        text.matches(r#""event":"ins_unavailable""#).count(),
        1,
        "{text}"
    );
    assert_eq!(
        text.matches(r#""event":"ins_available""#).count(),
        1,
        "{text}"
    );
    assert!(
        text.find(r#""event":"ins_unavailable""#) < text.find(r#""event":"ins_available""#),
        "{text}"
    );
    let first_ins = ins_ticks.iter().position(|&v| v);
    assert!(
        first_ins.is_some_and(|i| i >= 30 && ins_ticks[i..].iter().all(|&v| v)),
        "{ins_ticks:?}"
    );
    for said in ["driftguard: ins unavailable: ", "driftguard: ins available"] {
        assert_eq!(
            texts.iter().filter(|t| t.starts_with(said)).count(),
            1,
            "{said}: {texts:?}"
        );
    }
}

/// A scripted brain whose rollback has (or has not) happened.
#[derive(Debug, Default)]
struct Rollback {
    rolled_back: bool,
    resumed: u64,
}

impl Brain for Rollback {
    fn describe(&self) -> String {
        "rollback".to_owned()
    }
    fn on_telemetry(&mut self, _now_us: MonitorUs, _t: &Telemetry, _out: &mut BrainOutput) {}
    fn on_command_outcome(&mut self, _now_us: MonitorUs, _c: &Completion, _out: &mut BrainOutput) {}
    fn on_link_state(&mut self, _now_us: MonitorUs, _state: LinkState) {}
    fn resume_gnss(&mut self, _now_us: MonitorUs) -> bool {
        if self.rolled_back {
            self.resumed += 1;
        }
        self.rolled_back
    }
    fn spoofing_state(&self) -> SpoofingState {
        SpoofingState::Detected
    }
    fn ticks(&self) -> u64 {
        0
    }
}

const RESUME: Command = Command::SetEkfSourceSet { set: 1 };

fn companion(system_id: u8) -> Target {
    Target {
        system_id,
        component_id: crate::link::vocab::COMPANION_COMPONENT_ID,
    }
}

/// A connected core around `brain` (system 1); the connection's traffic dropped.
fn connected<B: Brain>(brain: B, log: &Shared) -> Core<B> {
    let mut c = test_core(brain, log, |_| {});
    let mut out = Outbox::default();
    c.on_frame(
        m(0),
        &SyntheticAutopilot { system_id: 1 }.heartbeat(4),
        &mut out,
    )
    .expect("the core call succeeds");
    c
}

#[test]
fn a_timesync_request_of_the_vehicle_is_answered_on_the_fixes_clock() {
    fn answer<B: Brain>(
        c: &mut Core<B>,
        now_us: MonitorUs,
        frame: impl Inbound,
    ) -> Vec<(i64, i64, u8, u8)> {
        let mut out = Outbox::default();
        c.on_frame(now_us, &frame, &mut out)
            .expect("the core call succeeds");
        out.timesyncs()
    }
    let log = Shared::default();
    let mut c = test_core(Ticking::default(), &log, |_| {});
    let ap = SyntheticAutopilot { system_id: 1 };
    let broadcast = Target {
        system_id: 0,
        component_id: 0,
    };
    let ts1 = 123_456_789_012;
    answer(&mut c, m(0), ap.heartbeat(4));
    // No fix yet: no clock to answer on.
    assert!(answer(&mut c, m(100), ap.timesync(0, ts1, broadcast)).is_empty());
    assert_eq!(c.stats().timesyncs_unanswered, 1);
    // A fix stamped 7 s (vehicle boot time) arrives at monitor time 1 s.
    let fix = ap.gps_fix_3d(7_000_000, 473_977_420, 85_455_940, 508_000);
    answer(&mut c, m(1_000_000), fix);
    assert_eq!(c.brain().ticks, 1);
    // Broadcast and to us, 0.25 s later: tc1 = 7.25 s in ns, ts1 mirrored, to
    // the requester.
    assert_eq!(
        answer(&mut c, m(1_250_000), ap.timesync(0, ts1, broadcast)),
        [(7_250_000_000, ts1, 1, 1)]
    );
    assert_eq!(
        answer(&mut c, m(1_500_000), ap.timesync(0, ts1 + 1, companion(1))),
        [(7_500_000_000, ts1 + 1, 1, 1)]
    );
    // Not requests to us: a response (tc1 ≠ 0), a request to the autopilot or
    // to another system's companion, a request from another system.
    let stranger = SyntheticAutopilot { system_id: 2 };
    for frame in [
        ap.timesync(42, ts1, broadcast),
        ap.timesync(0, ts1, Target::autopilot(1)),
        ap.timesync(0, ts1, companion(2)),
        stranger.timesync(0, ts1, broadcast),
    ] {
        assert!(answer(&mut c, m(1_600_000), frame).is_empty());
    }
    assert_eq!(c.stats().timesyncs_answered, 2);
    assert_eq!(c.brain().ticks, 1, "a request is not a tick");
}

#[test]
fn resume_gnss_before_a_rollback_is_denied_and_changes_nothing() {
    let log = Shared::default();
    let mut c = connected(Rollback::default(), &log);
    let ap = SyntheticAutopilot { system_id: 1 };
    let before = log.text();
    let mut out = Outbox::default();
    c.on_frame(
        m(1_000),
        &ap.routed_command(255, 190, companion(1), &RESUME),
        &mut out,
    )
    .expect("the core call succeeds");
    assert_eq!(
        out.command_acks(),
        [(42_007, CommandResult::Denied, 255, 190)],
        "DENIED, to the sender"
    );
    assert_eq!(out.len(), 1, "nothing but the ack: {:?}", &*out);
    assert_eq!(log.text(), before, "nothing logged");
    assert_eq!(c.brain().resumed, 0);
    let s = c.stats();
    assert_eq!((s.companion_commands, s.gnss_resumes), (1, 0));
    // Another source set, another command to us: DENIED, UNSUPPORTED.
    out.clear();
    let set2 = Command::SetEkfSourceSet { set: 2 };
    c.on_frame(
        m(1_000),
        &ap.routed_command(255, 190, companion(1), &set2),
        &mut out,
    )
    .expect("the core call succeeds");
    let rtl = Command::SetMode(crate::link::vocab::CopterMode::Rtl);
    c.on_frame(
        m(1_000),
        &ap.routed_command(255, 190, companion(1), &rtl),
        &mut out,
    )
    .expect("the core call succeeds");
    assert_eq!(
        out.command_acks(),
        [
            (42_007, CommandResult::Denied, 255, 190),
            (rtl.command_id(), CommandResult::Unsupported, 255, 190)
        ]
    );
}

#[test]
fn resume_gnss_after_the_rollback_is_accepted_logged_and_said() {
    let log = Shared::default();
    let brain = Rollback {
        rolled_back: true,
        resumed: 0,
    };
    let mut c = connected(brain, &log);
    let ap = SyntheticAutopilot { system_id: 1 };
    let mut out = Outbox::default();
    c.on_frame(
        m(1_000),
        &ap.routed_command(255, 190, companion(1), &RESUME),
        &mut out,
    )
    .expect("the core call succeeds");
    assert_eq!(
        out.command_acks(),
        [(42_007, CommandResult::Accepted, 255, 190)]
    );
    assert_eq!(
        out.texts(),
        ["driftguard: GNSS re-admitted by operator command"]
    );
    assert_eq!(c.brain().resumed, 1);
    assert!(
        log.text()
            .contains(r#"{"event":"gnss_resumed","t_us":0,"system_id":255,"component_id":190}"#),
        "{}",
        log.text()
    );
    assert_eq!(c.stats().gnss_resumes, 1);
    // The autopilot itself may send it too (its own routing, component 1).
    out.clear();
    c.on_frame(
        m(2_000),
        &ap.routed_command(1, 1, companion(1), &RESUME),
        &mut out,
    )
    .expect("the core call succeeds");
    assert_eq!(
        out.command_acks(),
        [(42_007, CommandResult::Accepted, 1, 1)]
    );
}

#[test]
fn resume_gnss_to_the_autopilot_or_another_system_is_not_ours() {
    let log = Shared::default();
    let brain = Rollback {
        rolled_back: true,
        resumed: 0,
    };
    let mut c = connected(brain, &log);
    let ap = SyntheticAutopilot { system_id: 1 };
    let before = log.text();
    let mut out = Outbox::default();
    for (sender, target) in [
        ((255, 190), Target::autopilot(1)),
        ((255, 190), companion(2)),
        ((255, 190), Target::autopilot(0)),
        ((1, 1), Target::autopilot(1)),
        ((1, 1), companion(2)),
    ] {
        c.on_frame(
            m(1_000),
            &ap.routed_command(sender.0, sender.1, target, &RESUME),
            &mut out,
        )
        .expect("the core call succeeds");
    }
    assert!(out.command_acks().is_empty(), "{:?}", &*out);
    assert!(out.is_empty(), "{:?}", &*out);
    assert_eq!(c.brain().resumed, 0);
    assert_eq!(log.text(), before);
    assert_eq!(c.stats().companion_commands, 0);
}

/// A core around [`Counting`] that probes the readiness of `policy` at connect.
fn probing(log: &Shared, policy: &str) -> Core<Counting> {
    let policy = crate::monitor::Policy::parse(policy).expect("a valid policy");
    test_core(Counting::default(), log, |cfg| {
        cfg.streams.imu_us = None;
        cfg.streams.attitude_us = None;
        cfg.streams.scaled_pressure_us = None;
        cfg.readiness = Some(policy);
    })
}

/// The SITL's defaults: a vehicle configured for `extnav`.
const GOOD: [(&str, f32); 9] = [
    ("AHRS_EKF_TYPE", 3.0),
    ("EK3_ENABLE", 1.0),
    ("EK3_SRC2_POSXY", 6.0),
    ("EK3_SRC2_VELXY", 6.0),
    ("EK3_SRC2_POSZ", 1.0),
    ("EK3_SRC2_VELZ", 0.0),
    ("EK3_SRC2_YAW", 1.0),
    ("EK3_SRC_OPTIONS", 0.0),
    ("VISO_TYPE", 1.0),
];

fn readiness_lines(log: &Shared) -> Vec<String> {
    log.text()
        .lines()
        .filter(|l| l.contains(r#""event":"readiness""#))
        .map(str::to_owned)
        .collect()
}

#[test]
fn at_connect_the_parameters_are_asked_for_and_a_ready_vehicle_is_logged_once() {
    let log = Shared::default();
    let mut c = probing(&log, "extnav,mode:land");
    let ap = SyntheticAutopilot { system_id: 1 };
    let mut out = Outbox::default();
    c.on_frame(m(10), &ap.heartbeat(4), &mut out).expect("core");
    let asked: Vec<String> = out.param_requests().into_iter().map(|r| r.0).collect();
    assert_eq!(asked, GOOD.map(|(n, _)| n.to_owned()));
    assert!(out.param_requests().iter().all(|r| (r.1, r.2) == (1, 1)));
    for (i, (name, v)) in GOOD.iter().enumerate() {
        out.clear();
        c.on_frame(m(20 + i as u64), &ap.param_value(name, *v), &mut out)
            .expect("core");
    }
    assert!(out.texts().is_empty(), "{:?}", out.texts());
    assert_eq!(
        readiness_lines(&log),
        [
            r#"{"event":"readiness","t_us":0,"ready":true,"summary":"fallback ready: extnav, mode:LAND","findings":["extnav ready","mode:LAND ready"]}"#
        ]
    );
    // Later answers and later seconds change nothing.
    c.on_frame(m(100), &ap.param_value("VISO_TYPE", 0.0), &mut out)
        .expect("core");
    c.on_timer(m(10_000_000), &mut out).expect("core");
    assert_eq!(readiness_lines(&log).len(), 1);
}

#[test]
fn a_wrong_parameter_is_a_statustext_and_a_decision_log_line() {
    let log = Shared::default();
    let mut c = probing(&log, "extnav");
    let ap = SyntheticAutopilot { system_id: 1 };
    let mut out = Outbox::default();
    c.on_frame(m(10), &ap.heartbeat(4), &mut out).expect("core");
    for (name, v) in GOOD {
        let v = if name == "EK3_SRC2_POSXY" { 0.0 } else { v };
        out.clear();
        c.on_frame(m(20), &ap.param_value(name, v), &mut out)
            .expect("core");
    }
    let texts = out.texts().concat();
    assert_eq!(
        texts,
        "driftguard: extnav not ready: EK3_SRC2_POSXY = 0 (None), needs 6 (ExternalNav)"
    );
    let lines = readiness_lines(&log);
    assert_eq!(lines.len(), 1);
    assert!(lines[0].contains(r#""ready":false"#), "{}", lines[0]);
    assert!(
        lines[0].contains("extnav not ready: EK3_SRC2_POSXY = 0 (None), needs 6 (ExternalNav)"),
        "{}",
        lines[0]
    );
}

#[test]
fn an_autopilot_that_does_not_answer_is_asked_three_times_then_unknown() {
    let log = Shared::default();
    let mut c = probing(&log, "extnav");
    let ap = SyntheticAutopilot { system_id: 1 };
    let mut out = Outbox::default();
    c.on_frame(m(0), &ap.heartbeat(4), &mut out).expect("core");
    let mut rounds = usize::from(!out.param_requests().is_empty());
    let mut texts = Vec::new();
    for s in 1..=4u64 {
        out.clear();
        c.on_timer(m(s * 1_000_000), &mut out).expect("core");
        c.on_frame(m(s * 1_000_000 + 1), &ap.heartbeat(4), &mut out)
            .expect("core");
        rounds += usize::from(!out.param_requests().is_empty());
        texts.extend(out.texts());
        if s < 3 {
            assert!(readiness_lines(&log).is_empty(), "judged early at {s} s");
        }
    }
    assert_eq!(rounds, 3);
    // One text for the step, not one per parameter.
    let all = texts.concat();
    assert!(
        all.contains("driftguard: extnav unknown: 9 parameter(s) not answered in 3 s"),
        "{texts:?}"
    );
    assert_eq!(all.matches("unknown").count(), 1, "{texts:?}");
    let lines = readiness_lines(&log);
    assert_eq!(lines.len(), 1);
    assert!(
        lines[0].contains("extnav unknown: VISO_TYPE not answered in 3 s"),
        "{}",
        lines[0]
    );
    assert!(lines[0].contains(r#""ready":false"#), "{}", lines[0]);
}

#[test]
fn without_a_policy_to_probe_nothing_is_asked() {
    let log = Shared::default();
    let mut c = core(&log);
    let ap = SyntheticAutopilot { system_id: 7 };
    let mut out = Outbox::default();
    c.on_frame(m(10), &ap.heartbeat(4), &mut out).expect("core");
    c.on_timer(m(5_000_000), &mut out).expect("core");
    assert!(out.param_requests().is_empty());
    assert!(readiness_lines(&log).is_empty());
}
