//! The daemon core's ExternalNav output (issue 14), sans-IO on explicit times: a
//! scripted brain hands the core an estimate on some ticks (as the real brain copies
//! `Decision::extnav`), and the core's outbox must carry one ODOMETRY per such tick,
//! to the known vehicle only, NED about its origin and labelled for its autopilot,
//! ahead of the tick's setpoint and named values, with one
//! MAV_CMD_EXTERNAL_POSITION_ESTIMATE at the first tick of each stream whose refusal
//! changes nothing.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{Shared, autopilot_ack as ack};

use driftguard::config::{LogLevel, Mode, MonitorConfig};
use driftguard::daemon::{Brain, BrainOutput, Core, CoreConfig};
use driftguard::link::MavlinkVersion;
use driftguard::link::command::{CommandConfig, Completion};
use driftguard::link::frame::Outbox;
use driftguard::link::peer::SyntheticAutopilot;
use driftguard::link::tlog::TlogWriter;
use driftguard::link::vocab::Identity;
use driftguard::link::vocab::{SpoofingState, TargetSystem, Telemetry, offset_lat_lon_deg};
use driftguard::link::{MavHeader, MavMessage, dialect};
use driftguard::monitor::ExtNavEstimate;
use driftguard::monitor::decision_log::DecisionLog;
use driftguard::monitor::watchdog::LinkState;

/// The vehicle: system 1's autopilot (component 1).
const VEHICLE: SyntheticAutopilot = SyntheticAutopilot { system_id: 1 };
/// The header of the vehicle's frames.
const AUTOPILOT: MavHeader = MavHeader {
    system_id: 1,
    component_id: 1,
    sequence: 0,
};

const HOME_LAT_DEG: f64 = 47.397_742;
const HOME_LON_DEG: f64 = 8.545_594;

/// Hands the core an estimate on the ticks `extnav_ticks` contains (1-based).
struct ExtNavBrain {
    ticks: u64,
    extnav_ticks: Vec<u64>,
}

impl ExtNavBrain {
    fn estimate(tick: u64) -> ExtNavEstimate {
        ExtNavEstimate {
            t_us: 1_000_000 + tick * 200_000,
            pos_enu_m: [100.0 + tick as f64, 200.0, 30.0],
            vel_enu_m_s: [1.0, 2.0, -0.5],
            pos_sigma_m: [3.0, 4.0, 5.0],
            vel_sigma_m_s: [0.3, 0.4, 0.5],
        }
    }
}

impl Brain for ExtNavBrain {
    fn describe(&self) -> String {
        "extnav".to_owned()
    }
    fn on_telemetry(
        &mut self,
        _now_us: driftguard::time::MonitorUs,
        t: &Telemetry,
        out: &mut BrainOutput,
    ) {
        let Telemetry::GpsRaw(_) = t else { return };
        self.ticks += 1;
        out.setpoint_ned_m_s = Some([1.0, 0.0, 0.0]);
        out.values.push(("tick", self.ticks as f32));
        if self.extnav_ticks.contains(&self.ticks) {
            out.extnav = Some(Self::estimate(self.ticks));
        }
    }
    fn on_command_outcome(
        &mut self,
        _now_us: driftguard::time::MonitorUs,
        _c: &Completion,
        _out: &mut BrainOutput,
    ) {
    }
    fn on_link_state(&mut self, _now_us: driftguard::time::MonitorUs, _state: LinkState) {}
    fn spoofing_state(&self) -> SpoofingState {
        SpoofingState::Detected
    }
    fn ticks(&self) -> u64 {
        self.ticks
    }
}

fn core(extnav_ticks: Vec<u64>, log: &Shared) -> Core<ExtNavBrain> {
    let cfg = CoreConfig {
        mode: Mode::Fly,
        target: TargetSystem::FirstAutopilot,
        heartbeat_timeout_us: 60_000_000,
        streams: MonitorConfig::default().streams,
        commands: CommandConfig {
            ack_timeout_us: 1_000_000,
            max_attempts: 3,
            in_progress_timeout_us: 10_000_000,
        },
        response_text: "ekf-source,extnav".to_owned(),
        passive: false,
        readiness: None,
    };
    let brain = ExtNavBrain {
        ticks: 0,
        extnav_ticks,
    };
    Core::new(
        cfg,
        brain,
        DecisionLog::new(Box::new(log.clone()), LogLevel::Event),
    )
    .unwrap()
}

/// The vehicle's HOME_POSITION at home, `local_ned_m` from its local origin.
fn home(local_ned_m: [f32; 3]) -> (MavHeader, MavMessage) {
    let home = MavMessage::HOME_POSITION(dialect::HOME_POSITION_DATA {
        latitude: (HOME_LAT_DEG * 1e7).round() as i32,
        longitude: (HOME_LON_DEG * 1e7).round() as i32,
        altitude: 500_000,
        x: local_ned_m[0],
        y: local_ned_m[1],
        z: local_ned_m[2],
        q: [1.0, 0.0, 0.0, 0.0],
        approach_x: 0.0,
        approach_y: 0.0,
        approach_z: 0.0,
        time_usec: 0,
    });
    (AUTOPILOT, home)
}

/// `ap`'s `i`-th fix (every 200 ms from 1 s), at home.
fn gps(ap: &SyntheticAutopilot, i: u64) -> (MavHeader, MavMessage) {
    ap.gps_fix_3d(
        1_000_000 + i * 200_000,
        (HOME_LAT_DEG * 1e7) as i32,
        (HOME_LON_DEG * 1e7) as i32,
        500_000,
    )
}

/// The vehicle's COMMAND_ACK of `command` with `result`.
fn vehicle_ack(command: dialect::MavCmd, result: dialect::MavResult) -> (MavHeader, MavMessage) {
    (AUTOPILOT, ack(command, result))
}

/// Feed one frame at `now_us`; the outbox it produced.
fn feed<B: Brain>(core: &mut Core<B>, now_us: u64, frame: (MavHeader, MavMessage)) -> Outbox {
    let mut out = Outbox::default();
    core.on_frame(
        driftguard::time::MonitorUs::from_us(now_us),
        &frame,
        &mut out,
    )
    .unwrap();
    out
}

fn position_estimates(out: &Outbox) -> Vec<dialect::COMMAND_INT_DATA> {
    out.iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_INT(c)
                if c.command == dialect::MavCmd::MAV_CMD_EXTERNAL_POSITION_ESTIMATE =>
            {
                Some(c.clone())
            }
            _ => None,
        })
        .collect()
}

fn index_of(out: &Outbox, f: impl Fn(&MavMessage) -> bool) -> Option<usize> {
    out.iter().position(f)
}

#[test]
fn extnav_ticks_send_one_odometry_each_and_one_position_estimate_per_stream() {
    let log = Shared::default();
    // Ticks 3..=7 stream, 8..=9 do not, 10..=11 stream again.
    let mut core = core(vec![3, 4, 5, 6, 7, 10, 11], &log);
    let mut now = 0;
    feed(&mut core, now, VEHICLE.heartbeat(4));
    feed(&mut core, now, home([0.0, 0.0, 0.0]));
    let mut all = Vec::new();
    for i in 1..=11u64 {
        now += 200_000;
        let out = feed(&mut core, now, gps(&VEHICLE, i));
        let odo = out.odometries();
        let pe = position_estimates(&out);
        let streaming = [3, 4, 5, 6, 7, 10, 11].contains(&i);
        assert_eq!(odo.len(), usize::from(streaming), "tick {i}: {odo:?}");
        assert_eq!(pe.len(), usize::from(i == 3 || i == 10), "tick {i}");
        if streaming {
            let (t_us, pos_ned, frame_id, child, reset) = odo[0];
            assert_eq!(t_us, 1_000_000 + i * 200_000, "the estimate's own time");
            // ENU (100 + i, 200, 30) about home = NED (200, 100 + i, −30).
            assert_eq!(pos_ned, [200.0, 100.0 + i as f32, -30.0]);
            assert_eq!(
                (frame_id, child),
                (20, 12),
                "ArduPilot's LOCAL_FRD / BODY_FRD"
            );
            assert_eq!(reset, if i < 10 { 1 } else { 2 }, "a new stream is a reset");
            // Before the tick's setpoint and named values (the lockstep tick message).
            let o = index_of(&out, |m| matches!(m, MavMessage::ODOMETRY(_))).unwrap();
            let sp = index_of(&out, |m| {
                matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_))
            })
            .unwrap();
            let nv = index_of(&out, |m| matches!(m, MavMessage::NAMED_VALUE_FLOAT(_))).unwrap();
            assert!(o < sp && o < nv, "tick {i}: {:?}", &*out);
        }
        if let Some(c) = pe.first() {
            let est = ExtNavBrain::estimate(i);
            let (lat, lon) = offset_lat_lon_deg(
                HOME_LAT_DEG,
                HOME_LON_DEG,
                est.pos_enu_m[1],
                est.pos_enu_m[0],
            );
            assert_eq!(c.frame, dialect::MavFrame::MAV_FRAME_GLOBAL);
            // Home as HOME_POSITION carries it (degE7), offset by the estimate.
            assert!(
                (f64::from(c.x) * 1e-7 - lat).abs() < 2e-7,
                "{} vs {lat}",
                c.x
            );
            assert!(
                (f64::from(c.y) * 1e-7 - lon).abs() < 2e-7,
                "{} vs {lon}",
                c.y
            );
            assert_eq!(c.param3, 4.0, "accuracy = the larger horizontal σ");
            assert_eq!((c.target_system, c.target_component), (1, 1));
            // Sent before the ODOMETRY of the same tick (the stream then overrides it).
            let p = index_of(&out, |m| matches!(m, MavMessage::COMMAND_INT(_))).unwrap();
            let o = index_of(&out, |m| matches!(m, MavMessage::ODOMETRY(_))).unwrap();
            assert!(p < o);
        }
        all.extend(out.iter().cloned());
        if i == 4 {
            // ArduPilot refuses the reset while it still fuses a position source:
            // logged, not escalated, not resent, and the stream goes on.
            let out = feed(
                &mut core,
                now,
                vehicle_ack(
                    dialect::MavCmd::MAV_CMD_EXTERNAL_POSITION_ESTIMATE,
                    dialect::MavResult::MAV_RESULT_FAILED,
                ),
            );
            assert!(out.is_empty(), "{:?}", &*out);
        }
    }
    let s = core.stats();
    assert_eq!(s.odometry_sent, 7);
    assert_eq!(s.odometry_skipped, 0);
    assert_eq!(s.position_estimates_sent, 2);
    assert_eq!(s.position_estimates_accepted, 0);
    assert_eq!(s.not_accepted, 0, "the refusal is not a command outcome");
    // Nothing but our own traffic: no COMMAND_LONG carries 43003.
    assert!(!all.iter().any(|m| matches!(m,
        MavMessage::COMMAND_LONG(c) if c.command == dialect::MavCmd::MAV_CMD_EXTERNAL_POSITION_ESTIMATE)));
    let out = feed(
        &mut core,
        now,
        vehicle_ack(
            dialect::MavCmd::MAV_CMD_EXTERNAL_POSITION_ESTIMATE,
            dialect::MavResult::MAV_RESULT_ACCEPTED,
        ),
    );
    assert!(out.is_empty());
    assert_eq!(core.stats().position_estimates_accepted, 1);
    core.finish().unwrap();
    // For scripts/interop/odometry_pymavlink.py: what the daemon sent, as a tlog that
    // an independent MAVLink stack decodes.
    if let Some(path) = std::env::var_os("DRIFTGUARD_EXTNAV_TLOG") {
        let mut w = TlogWriter::create_truncating(std::path::Path::new(&path)).unwrap();
        for (k, m) in all.iter().enumerate() {
            let header = Identity::companion(1).header(k as u8);
            w.write_message(k as u64 * 1_000, header, MavlinkVersion::V2, m)
                .unwrap();
        }
        w.flush().unwrap();
    }
}

#[test]
fn nothing_is_streamed_before_the_vehicle_home_is_known_nor_to_another_system() {
    let log = Shared::default();
    let mut core = core((1..=20).collect(), &log);
    let mut now = 0;
    // No vehicle yet: another system's fixes are not ticks, nothing goes out.
    let other = SyntheticAutopilot { system_id: 2 };
    feed(&mut core, now, VEHICLE.heartbeat(4));
    for i in 1..=3u64 {
        now += 200_000;
        let out = feed(&mut core, now, gps(&other, i));
        assert!(out.odometries().is_empty());
        // The vehicle's fixes tick, but without HOME_POSITION there is no origin.
        let out = feed(&mut core, now, gps(&VEHICLE, i));
        assert!(out.odometries().is_empty(), "no home, no ODOMETRY");
        assert!(position_estimates(&out).is_empty());
    }
    assert_eq!(core.stats().odometry_skipped, 3);
    feed(&mut core, now, home([0.0, 0.0, 0.0]));
    now += 200_000;
    let out = feed(&mut core, now, gps(&VEHICLE, 4));
    assert_eq!(out.odometries().len(), 1, "home known: streaming");
    assert_eq!(position_estimates(&out).len(), 1);
    assert_eq!(core.stats().odometry_sent, 1);
}

#[test]
fn a_px4_vehicle_gets_local_ned_frames_about_its_origin() {
    let log = Shared::default();
    let mut core = core(vec![1, 2], &log);
    feed(&mut core, 0, VEHICLE.px4_heartbeat(4));
    // Home 5 m north, 3 m west and 1 m below the autopilot's local origin.
    feed(&mut core, 0, home([5.0, -3.0, 1.0]));
    let out = feed(&mut core, 200_000, gps(&VEHICLE, 1));
    let MavMessage::ODOMETRY(o) = out
        .iter()
        .find(|m| matches!(m, MavMessage::ODOMETRY(_)))
        .unwrap()
    else {
        panic!()
    };
    assert_eq!(o.frame_id, dialect::MavFrame::MAV_FRAME_LOCAL_NED);
    assert_eq!(o.child_frame_id, dialect::MavFrame::MAV_FRAME_LOCAL_NED);
    assert!(o.q[0].is_nan(), "no attitude from us");
    // ENU (101, 200, 30) about home → NED (200, 101, −30) + home (5, −3, 1).
    assert_eq!((o.x, o.y, o.z), (205.0, 98.0, -29.0));
    // velocity ENU (1, 2, −0.5) → NED (2, 1, 0.5); σ ENU (3, 4, 5) → NED (4, 3, 5).
    assert_eq!((o.vx, o.vy, o.vz), (2.0, 1.0, 0.5));
    assert_eq!(
        (
            o.pose_covariance[0],
            o.pose_covariance[6],
            o.pose_covariance[11]
        ),
        (16.0, 9.0, 25.0)
    );
    assert!(o.pose_covariance[15].is_nan(), "attitude unknown");
    assert_eq!(o.reset_counter, 1);
}

#[test]
fn on_ardupilot_the_estimate_is_placed_about_the_ekf_origin_once_it_is_known() {
    let log = Shared::default();
    let mut core = core(vec![1, 2, 3], &log);
    let mut sent: Vec<MavMessage> = Vec::new();
    let out = feed(&mut core, 0, VEHICLE.heartbeat(4));
    sent.extend(out.iter().cloned());
    // ArduPilot's HOME_POSITION: x, y, z are zeros whatever the origin.
    let out = feed(&mut core, 0, home([0.0, 0.0, 0.0]));
    sent.extend(out.iter().cloned());
    let out = feed(&mut core, 200_000, gps(&VEHICLE, 1));
    sent.extend(out.iter().cloned());
    let (_, pos, _, _, reset) = out.odometries()[0];
    assert_eq!(
        (pos, reset),
        ([200.0, 101.0, -30.0], 1),
        "about home meanwhile"
    );
    // It asks for GPS_GLOBAL_ORIGIN (after the stream requests, one MAV_CMD in flight
    // at a time: the autopilot answers each).
    let mut asked = false;
    for _ in 0..50 {
        let Some(cmd) = sent.iter().find_map(|m| match m {
            MavMessage::COMMAND_LONG(c) => Some(c.clone()),
            _ => None,
        }) else {
            let out = feed(&mut core, 300_000, home([0.0, 0.0, 0.0]));
            sent = out.iter().cloned().collect();
            if sent.is_empty() {
                break;
            }
            continue;
        };
        asked |= cmd.command == dialect::MavCmd::MAV_CMD_REQUEST_MESSAGE && cmd.param1 == 49.0;
        let out = feed(
            &mut core,
            300_000,
            vehicle_ack(cmd.command, dialect::MavResult::MAV_RESULT_ACCEPTED),
        );
        sent.retain(|m| !matches!(m, MavMessage::COMMAND_LONG(c) if *c == cmd));
        sent.extend(out.iter().cloned());
    }
    assert!(asked, "REQUEST_MESSAGE(49) sent");
    // The EKF origin is 10 m south, 20 m east and 2 m below home.
    let (lat, lon) = offset_lat_lon_deg(HOME_LAT_DEG, HOME_LON_DEG, -10.0, 20.0);
    feed(
        &mut core,
        350_000,
        (
            AUTOPILOT,
            MavMessage::GPS_GLOBAL_ORIGIN(dialect::GPS_GLOBAL_ORIGIN_DATA {
                latitude: (lat * 1e7).round() as i32,
                longitude: (lon * 1e7).round() as i32,
                altitude: 498_000,
                time_usec: 0,
            }),
        ),
    );
    let out = feed(&mut core, 400_000, gps(&VEHICLE, 2));
    let (_, pos, _, _, reset) = out.odometries()[0];
    // NED (200, 102, −30) about home + home (10, −20, −2) about the origin.
    let want = [210.0f32, 82.0, -32.0];
    for (got, want) in pos.iter().zip(want) {
        assert!((got - want).abs() < 0.05, "{pos:?} vs {want:?}");
    }
    assert_eq!(reset, 2, "the placement moved: a reset for the autopilot");
    let out = feed(&mut core, 600_000, gps(&VEHICLE, 3));
    assert_eq!(out.odometries()[0].4, 2, "no further reset");
}
