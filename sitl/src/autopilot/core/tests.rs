//! Unit tests of the autopilot state machine: modes, commands, setpoints,
//! stream scheduling, the sensor streams, ExternalNav, the outcome.

use super::*;
use crate::scenario::Scenario;
use dialect::MavCmd as C;
use dialect::MavResult as R;
use mavlink::Message;

pub(super) fn ap(seed: u64) -> Autopilot {
    let w = World::new(&Scenario::paper().unwrap(), None, seed).unwrap();
    Autopilot::new(w, 1, 1)
}

pub(super) const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

pub(super) fn cmd(ap: &mut Autopilot, c: C, p: [f32; 7]) -> (dialect::MavResult, Vec<MavMessage>) {
    let msg = MavMessage::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command: c,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    });
    let mut out = Vec::new();
    ap.on_message(&GCS, &msg, 0, &mut out);
    let MavMessage::COMMAND_ACK(a) = out.remove(0) else {
        panic!("first reply is not an ack")
    };
    assert_eq!(
        (a.command, a.target_system, a.target_component),
        (c, 255, 190)
    );
    (a.result, out)
}

pub(super) fn p1(a: f32, b: f32) -> [f32; 7] {
    [a, b, 0.0, 0.0, 0.0, 0.0, 0.0]
}

fn setpoint(ap: &mut Autopilot, v_ned: [f32; 3], frame: dialect::MavFrame) {
    let msg =
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(dialect::SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: 0,
            x: 0.0,
            y: 0.0,
            z: 0.0,
            vx: v_ned[0],
            vy: v_ned[1],
            vz: v_ned[2],
            afx: 0.0,
            afy: 0.0,
            afz: 0.0,
            yaw: 0.0,
            yaw_rate: 0.0,
            type_mask: dialect::PositionTargetTypemask::from_bits_retain(3527),
            target_system: 1,
            target_component: 1,
            coordinate_frame: frame,
        });
    ap.on_message(&GCS, &msg, 0, &mut Vec::new());
}

pub(super) fn steps(ap: &mut Autopilot, n: usize) -> Vec<MavMessage> {
    let mut out = Vec::new();
    for _ in 0..n {
        ap.step(0, &mut out);
    }
    out
}

pub(super) fn names(v: &[MavMessage]) -> Vec<&'static str> {
    v.iter().map(|m| m.message_name()).collect()
}

#[test]
fn heartbeat_is_built_explicitly() {
    let a = ap(0);
    let MavMessage::HEARTBEAT(hb) = a.heartbeat() else {
        panic!()
    };
    // custom mode enabled 1 | guided 8 | stabilize 16 | armed 128.
    assert_eq!(hb.base_mode.bits(), 1 | 8 | 16 | 128);
    assert_eq!(
        (hb.custom_mode, hb.mavtype as u32, hb.autopilot as u32),
        (4, 2, 3)
    );
    assert_eq!(a.header().system_id, 1);
    assert_eq!(a.header().component_id, 1);
}

#[test]
fn guided_setpoints_are_ned_to_enu_and_time_out() {
    let mut a = ap(1);
    // North 2, east 1, down −1 (climbing 1 m/s).
    setpoint(
        &mut a,
        [2.0, 1.0, -1.0],
        dialect::MavFrame::MAV_FRAME_LOCAL_NED,
    );
    steps(&mut a, 8); // turn onto the course within the yaw-rate limit
    let v = a.world().observation().truth.vel_enu_m_s;
    assert!((v - Vector3::new(1.0, 2.0, 1.0)).norm() < 1e-9, "{v:?}");
    // Held until the guided timeout (3 s of world time), then stop.
    steps(&mut a, 8);
    assert!(a.world().observation().truth.vel_enu_m_s.norm() > 2.0);
    steps(&mut a, 1);
    assert_eq!(a.world().observation().truth.vel_enu_m_s.norm(), 0.0);
    // A body-frame setpoint is not obeyed (counted).
    setpoint(
        &mut a,
        [2.0, 0.0, 0.0],
        dialect::MavFrame::MAV_FRAME_BODY_FRD,
    );
    assert_eq!(a.counters().setpoints, 2);
    assert_eq!(a.counters().setpoints_ignored, 1);
}

#[test]
fn modes_change_only_with_custom_mode_flag_and_known_numbers() {
    let mut a = ap(2);
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_DO_SET_MODE, p1(0.0, 5.0)).0,
        R::MAV_RESULT_DENIED
    );
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_DO_SET_MODE, p1(1.0, 0.0)).0,
        R::MAV_RESULT_DENIED
    );
    assert_eq!(a.mode(), Mode::Guided);
    for m in Mode::ALL {
        let n = m.custom_mode() as f32;
        assert_eq!(
            cmd(&mut a, C::MAV_CMD_DO_SET_MODE, p1(1.0, n)).0,
            R::MAV_RESULT_ACCEPTED
        );
        assert_eq!(a.mode(), m);
        let MavMessage::HEARTBEAT(hb) = a.heartbeat() else {
            panic!()
        };
        assert_eq!(hb.custom_mode, m.custom_mode());
    }
    // In LOITER setpoints are ignored and the vehicle holds.
    cmd(&mut a, C::MAV_CMD_DO_SET_MODE, p1(1.0, 5.0));
    setpoint(
        &mut a,
        [3.0, 0.0, 0.0],
        dialect::MavFrame::MAV_FRAME_LOCAL_NED,
    );
    steps(&mut a, 3);
    assert_eq!(a.world().observation().truth.vel_enu_m_s.norm(), 0.0);
    assert_eq!(a.counters().setpoints_ignored, 1);
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_DO_PARACHUTE, p1(0.0, 0.0)).0,
        R::MAV_RESULT_UNSUPPORTED
    );
    assert_eq!(a.counters().unsupported, 1);
}

#[test]
fn rtl_returns_home_lands_and_disarms() {
    let mut a = ap(3);
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_DO_SET_MODE, p1(1.0, 6.0)).0,
        R::MAV_RESULT_ACCEPTED
    );
    let start_z = a.world().observation().truth.pos_enu_m.z;
    let mut near = None;
    for k in 0..60 {
        steps(&mut a, 1);
        let p = a.world().observation().truth.pos_enu_m;
        if p.x.hypot(p.y) < 4.0 {
            near = Some((k, p));
            break;
        }
    }
    let (k, p) = near.expect("RTL reaches home");
    assert!(k < 40, "{k} ticks");
    assert!((p.z - start_z).abs() < 1e-9, "RTL keeps its height first");
    // Disarming in the air fails, unless forced.
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_COMPONENT_ARM_DISARM, p1(0.0, 0.0)).0,
        R::MAV_RESULT_FAILED
    );
    assert!(a.armed());
    steps(&mut a, 200);
    assert_eq!(a.mode(), Mode::Land);
    assert!(!a.armed(), "disarmed after landing");
    let nav = a.world().observation().nav_pos_enu_m();
    assert!(nav.z <= LANDED_HEIGHT_M, "{nav:?}");
    assert!(nav.x.hypot(nav.y) < 8.0, "landed near home: {nav:?}");
    let MavMessage::HEARTBEAT(hb) = a.heartbeat() else {
        panic!()
    };
    assert_eq!(hb.base_mode.bits() & 128, 0);
    assert_eq!(hb.system_status, dialect::MavState::MAV_STATE_STANDBY);
    // On the ground disarming is fine, and arming again too.
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_COMPONENT_ARM_DISARM, p1(0.0, 0.0)).0,
        R::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_COMPONENT_ARM_DISARM, p1(1.0, 0.0)).0,
        R::MAV_RESULT_ACCEPTED
    );
}

#[test]
fn forced_disarm_and_takeoff() {
    let mut a = ap(4);
    let mut p = p1(1.0, 0.0);
    p[6] = 40.0;
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_NAV_TAKEOFF, p).0,
        R::MAV_RESULT_ACCEPTED
    );
    let pos0 = a.world().observation().truth.pos_enu_m;
    steps(&mut a, 30);
    let pos = a.world().observation().truth.pos_enu_m;
    assert!((pos.z - 40.0).abs() < 4.0, "{pos:?}");
    // Orbit radius ≈ 5.2 m/s / (60°/s) ≈ 5 m at a 3 m/s climb.
    assert!(
        (pos - pos0).xy().norm() < 15.0,
        "climbed over the spot: {pos0:?} -> {pos:?}"
    );
    p[6] = 1.0e4;
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_NAV_TAKEOFF, p).0,
        R::MAV_RESULT_DENIED
    );
    let forced = p1(0.0, FORCE_DISARM_MAGIC);
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_COMPONENT_ARM_DISARM, forced).0,
        R::MAV_RESULT_ACCEPTED
    );
    assert!(!a.armed());
    p[6] = 50.0;
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_NAV_TAKEOFF, p).0,
        R::MAV_RESULT_FAILED
    );
}

#[test]
fn streams_follow_the_requested_intervals_on_the_world_clock() {
    let mut a = ap(5);
    assert!(steps(&mut a, 3).is_empty(), "nothing streams unasked");
    // 1 s: the first instance at once (with its named values), then
    // every 5 ticks of 0.2 s.
    let (r, now) = cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(24.0, 1e6));
    assert_eq!(r, R::MAV_RESULT_ACCEPTED);
    assert_eq!(
        names(&now),
        ["GPS_RAW_INT", "NAMED_VALUE_FLOAT", "NAMED_VALUE_FLOAT"]
    );
    let gps_per_tick: Vec<usize> = (0..10)
        .map(|_| {
            names(&steps(&mut a, 1))
                .iter()
                .filter(|n| **n == "GPS_RAW_INT")
                .count()
        })
        .collect();
    assert_eq!(gps_per_tick, [0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);
    // Faster than the tick: every tick; and the order within a tick.
    cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(24.0, 1e5));
    cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(246.0, 1e5));
    cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(33.0, 1e5));
    assert_eq!(
        names(&steps(&mut a, 1)),
        [
            "ADSB_VEHICLE",
            "GLOBAL_POSITION_INT",
            "GPS_RAW_INT",
            "NAMED_VALUE_FLOAT",
            "NAMED_VALUE_FLOAT"
        ]
    );
    // Off again.
    for id in [24.0, 246.0, 33.0] {
        assert_eq!(
            cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(id, -1.0)).0,
            R::MAV_RESULT_ACCEPTED
        );
    }
    assert!(steps(&mut a, 5).is_empty());
    // Unknown ids (RC_CHANNELS: the SITL has no RC) are denied, with ArduPilot's
    // STATUSTEXT; a one-shot request answers after the ack.
    let (r, text) = cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(65.0, 1e5));
    assert_eq!(
        (r, names(&text)),
        (R::MAV_RESULT_DENIED, vec!["STATUSTEXT"])
    );
    let (r, once) = cmd(&mut a, C::MAV_CMD_REQUEST_MESSAGE, p1(242.0, 0.0));
    assert_eq!(
        (r, names(&once)),
        (R::MAV_RESULT_ACCEPTED, vec!["HOME_POSITION"])
    );
    #[allow(deprecated)]
    let (r, once) = cmd(&mut a, C::MAV_CMD_GET_HOME_POSITION, p1(0.0, 0.0));
    assert_eq!(
        (r, names(&once)),
        (R::MAV_RESULT_ACCEPTED, vec!["HOME_POSITION"])
    );
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_REQUEST_MESSAGE, p1(24.5, 0.0)).0,
        R::MAV_RESULT_DENIED
    );
}

#[test]
#[allow(deprecated)]
fn legacy_data_streams_never_override_message_intervals() {
    let mut a = ap(10);
    let mut out = Vec::new();
    let rds = |id, rate, start| {
        MavMessage::REQUEST_DATA_STREAM(dialect::REQUEST_DATA_STREAM_DATA {
            req_message_rate: rate,
            target_system: 1,
            target_component: 1,
            req_stream_id: id,
            start_stop: start,
        })
    };
    // The companion asked for GPS every tick (200 ms)…
    cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(24.0, 2e5));
    // …then a GCS in the middle asks for everything at 1 Hz.
    a.on_message(
        &GCS,
        &rds(dialect::MavDataStream::MAV_DATA_STREAM_ALL, 1, 1),
        0,
        &mut out,
    );
    assert_eq!(
        names(&out),
        [
            "SYS_STATUS",
            "BATTERY_STATUS",
            "EKF_STATUS_REPORT",
            "SIM_STATE",
            "ADSB_VEHICLE",
            "VFR_HUD",
            "LOCAL_POSITION_NED",
            "GLOBAL_POSITION_INT"
        ],
        "no ack (legacy message); first instances at once; GPS not restarted"
    );
    let count = |v: &[MavMessage], n: &str| names(v).iter().filter(|x| **x == n).count();
    let five = steps(&mut a, 5);
    assert_eq!(
        count(&five, "GPS_RAW_INT"),
        5,
        "GPS keeps the companion's rate"
    );
    assert_eq!(count(&five, "SIM_STATE"), 1, "1 Hz");
    // Stopping ALL stops what it started, not the companion's GPS.
    a.on_message(
        &GCS,
        &rds(dialect::MavDataStream::MAV_DATA_STREAM_ALL, 0, 0),
        0,
        &mut out,
    );
    let five = steps(&mut a, 5);
    assert_eq!(
        names(&five)
            .iter()
            .filter(|n| **n != "NAMED_VALUE_FLOAT")
            .count(),
        5
    );
    assert_eq!(count(&five, "GPS_RAW_INT"), 5);
}

const SENSOR_IDS: [u32; 5] = [105, 26, 27, 30, 29];
const SENSOR_NAMES: [&str; 5] = [
    "HIGHRES_IMU",
    "SCALED_IMU",
    "RAW_IMU",
    "ATTITUDE",
    "SCALED_PRESSURE",
];

fn highres_stamps(v: &[MavMessage]) -> Vec<u64> {
    v.iter()
        .filter_map(|m| match m {
            MavMessage::HIGHRES_IMU(d) => Some(d.time_usec),
            _ => None,
        })
        .collect()
}

#[test]
fn sensor_streams_send_every_sample_before_the_fix() {
    let mut a = ap(12);
    assert!(steps(&mut a, 2).is_empty(), "nothing streams unasked");
    for (id, name) in SENSOR_IDS.iter().zip(SENSOR_NAMES) {
        let (r, now) = cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(*id as f32, 2e4));
        assert_eq!(r, R::MAV_RESULT_ACCEPTED);
        assert_eq!(names(&now), [name], "the first instance at once");
    }
    cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(24.0, 2e5));
    // Tick 3 (t = 0.4 → 0.6 s, boot 1.4 → 1.6 s): 10 samples × 5, then the fix.
    let out = steps(&mut a, 1);
    let n = names(&out);
    assert_eq!(n.len(), 50 + 3, "{n:?}");
    for chunk in n[..50].chunks(5) {
        assert_eq!(chunk, SENSOR_NAMES);
    }
    assert_eq!(
        &n[50..],
        ["GPS_RAW_INT", "NAMED_VALUE_FLOAT", "NAMED_VALUE_FLOAT"]
    );
    let want: Vec<u64> = (1..=10).map(|i| 1_400_000 + 20_000 * i).collect();
    assert_eq!(highres_stamps(&out), want);
    let ms: Vec<u32> = out
        .iter()
        .filter_map(|m| match m {
            MavMessage::SCALED_IMU(d) => Some(d.time_boot_ms),
            MavMessage::ATTITUDE(d) => Some(d.time_boot_ms),
            MavMessage::SCALED_PRESSURE(d) => Some(d.time_boot_ms),
            _ => None,
        })
        .collect();
    let want_ms: Vec<u32> = (1..=10).flat_map(|i| [1400 + 20 * i; 3]).collect();
    assert_eq!(ms, want_ms);
    let MavMessage::GPS_RAW_INT(g) = &out[50] else {
        panic!()
    };
    assert_eq!(g.time_usec, 1_600_000, "the last sample is at the fix time");
    // Hovering: about 1 g up, i.e. z ≈ −9.81 m/s² FRD, −1000 mG; RAW_IMU =
    // SCALED_IMU; ISA pressure at ~140 m.
    for m in &out[..50] {
        match m {
            MavMessage::HIGHRES_IMU(d) => {
                assert!((d.zacc + 9.806_65).abs() < 0.3, "{d:?}");
                assert_eq!(d.fields_updated.bits(), 0b1_1010_0011_1111);
                assert!(d.abs_pressure > 990.0 && d.abs_pressure < 1002.0, "{d:?}");
                assert!((d.pressure_alt - 140.0).abs() < 20.0, "{d:?}");
            }
            MavMessage::SCALED_IMU(d) => assert!((d.zacc + 1000).abs() < 30, "{d:?}"),
            MavMessage::SCALED_PRESSURE(d) => {
                assert!(d.press_abs > 990.0 && d.press_abs < 1002.0, "{d:?}");
                assert_eq!(d.press_diff, 0.0);
                assert!(d.temperature > 1300 && d.temperature < 1500, "{d:?}");
            }
            MavMessage::ATTITUDE(d) => {
                assert!(d.roll.abs() < 0.02 && d.pitch.abs() < 0.02, "{d:?}")
            }
            _ => {}
        }
    }
    let scaled: Vec<[i16; 3]> = out
        .iter()
        .filter_map(|m| match m {
            MavMessage::SCALED_IMU(d) => Some([d.xacc, d.yacc, d.zacc]),
            _ => None,
        })
        .collect();
    let raw: Vec<[i16; 3]> = out
        .iter()
        .filter_map(|m| match m {
            MavMessage::RAW_IMU(d) => Some([d.xacc, d.yacc, d.zacc]),
            _ => None,
        })
        .collect();
    assert_eq!(scaled, raw, "RAW_IMU carries the scaled mG values");
    // 100 ms (5 sample periods): every 5th sample, at i = 5 and 10.
    for id in SENSOR_IDS {
        cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(id as f32, -1.0));
        cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(id as f32, 1e5));
    }
    let out = steps(&mut a, 1);
    assert_eq!(highres_stamps(&out), [1_700_000, 1_800_000]);
    assert_eq!(names(&out).len(), 2 * 5 + 3);
    // 10 ms (below the sample period): every sample, no more.
    for id in SENSOR_IDS {
        cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(id as f32, 1e4));
    }
    let out = steps(&mut a, 2);
    assert_eq!(highres_stamps(&out).len(), 20);
    // Off again: only the fix.
    for id in SENSOR_IDS {
        cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(id as f32, -1.0));
    }
    assert_eq!(names(&steps(&mut a, 1)).len(), 3);
    // REQUEST_MESSAGE answers with the tick's last sample.
    let (r, once) = cmd(&mut a, C::MAV_CMD_REQUEST_MESSAGE, p1(105.0, 0.0));
    assert_eq!(
        (r, names(&once)),
        (R::MAV_RESULT_ACCEPTED, vec!["HIGHRES_IMU"])
    );
    assert_eq!(highres_stamps(&once), [a.time_boot_us()]);
}

/// Every frame of `n` ticks, encoded, with the sensor streams on or off.
fn encoded_run(seed: u64, sensors: bool, n: usize) -> (Vec<u8>, Vec<u8>) {
    let mut a = ap(seed);
    let mut all = Vec::new();
    for id in [24.0, 33.0, 108.0, 246.0] {
        all.extend(cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(id, 2e5)).1);
    }
    if sensors {
        for id in SENSOR_IDS {
            all.extend(cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(id as f32, 2e4)).1);
        }
    }
    cmd(&mut a, C::MAV_CMD_DO_SET_MODE, p1(1.0, 3.0));
    all.extend(steps(&mut a, n));
    let (mut per_tick, mut sensor) = (Vec::new(), Vec::new());
    for m in &all {
        let id = m.message_id();
        let buf = if ids::SENSOR_STREAMS.contains(&id) {
            &mut sensor
        } else {
            &mut per_tick
        };
        mavlink::write_v2_msg(buf, a.header(), m).unwrap();
    }
    (per_tick, sensor)
}

#[test]
fn sensor_streams_are_deterministic_and_leave_the_per_tick_streams_alone() {
    let (tick_a, sensor_a) = encoded_run(21, true, 60);
    let (tick_b, sensor_b) = encoded_run(21, true, 60);
    assert_eq!(
        (&tick_a, &sensor_a),
        (&tick_b, &sensor_b),
        "same seed, same bytes"
    );
    assert!(
        sensor_a.len() > 60 * 10 * 5 * 20,
        "{} bytes of sensors",
        sensor_a.len()
    );
    let (tick_c, sensor_c) = encoded_run(21, false, 60);
    assert!(sensor_c.is_empty());
    assert_eq!(
        tick_a, tick_c,
        "asking for the sensors changes no other frame"
    );
}

#[test]
#[allow(deprecated)]
fn legacy_raw_sensors_and_extra1_start_the_sensor_streams() {
    let mut a = ap(13);
    let rds = |id| {
        MavMessage::REQUEST_DATA_STREAM(dialect::REQUEST_DATA_STREAM_DATA {
            req_message_rate: 10,
            target_system: 1,
            target_component: 1,
            req_stream_id: id,
            start_stop: 1,
        })
    };
    let mut out = Vec::new();
    a.on_message(
        &GCS,
        &rds(dialect::MavDataStream::MAV_DATA_STREAM_RAW_SENSORS),
        0,
        &mut out,
    );
    a.on_message(
        &GCS,
        &rds(dialect::MavDataStream::MAV_DATA_STREAM_EXTRA1),
        0,
        &mut out,
    );
    assert_eq!(
        names(&out),
        ["RAW_IMU", "SCALED_PRESSURE", "ATTITUDE", "SIM_STATE"]
    );
    // 10 Hz = every 5th sample: two of each per tick, SIM_STATE once.
    let n = names(&steps(&mut a, 1));
    assert_eq!(
        n,
        [
            "RAW_IMU",
            "ATTITUDE",
            "SCALED_PRESSURE",
            "RAW_IMU",
            "ATTITUDE",
            "SCALED_PRESSURE",
            "SIM_STATE"
        ]
    );
}

#[test]
fn stamps_of_earlier_ticks_are_recognised() {
    let mut a = ap(6);
    assert_eq!(a.time_boot_ms(), 1000);
    assert!(!a.is_earlier_tick_stamp(1000));
    steps(&mut a, 3);
    assert_eq!(a.time_boot_ms(), 1600);
    assert_eq!(a.time_boot_us(), 1_600_000);
    for (stamp, earlier) in [
        (1000, true),
        (1200, true),
        (1400, true),
        (1600, false),
        (1100, false),
        (0, false),
        (999, false),
        (5000, false),
    ] {
        assert_eq!(a.is_earlier_tick_stamp(stamp), earlier, "{stamp}");
    }
}

pub(super) fn odo(
    frame_id: dialect::MavFrame,
    child: dialect::MavFrame,
    q: [f32; 4],
    pos_ned: [f32; 3],
    vel: [f32; 3],
) -> MavMessage {
    MavMessage::ODOMETRY(dialect::ODOMETRY_DATA {
        time_usec: 1,
        x: pos_ned[0],
        y: pos_ned[1],
        z: pos_ned[2],
        q,
        vx: vel[0],
        vy: vel[1],
        vz: vel[2],
        rollspeed: f32::NAN,
        pitchspeed: f32::NAN,
        yawspeed: f32::NAN,
        pose_covariance: [0.0; 21],
        velocity_covariance: [0.0; 21],
        frame_id,
        child_frame_id: child,
        reset_counter: 0,
        estimator_type: dialect::MavEstimatorType::MAV_ESTIMATOR_TYPE_UNKNOWN,
        quality: 0,
    })
}

#[test]
fn odometry_is_read_in_both_conventions_and_odd_frames_are_dropped() {
    use dialect::MavFrame as F;
    let mut a = ap(3);
    let mut out = Vec::new();
    // The local origin, on request: home (HOME_POSITION's x, y, z are 0).
    let (r, extra) = cmd(&mut a, C::MAV_CMD_REQUEST_MESSAGE, p1(49.0, 0.0));
    assert_eq!(
        (r, names(&extra)),
        (R::MAV_RESULT_ACCEPTED, vec!["GPS_GLOBAL_ORIGIN"])
    );
    cmd(&mut a, C::MAV_CMD_SET_EKF_SOURCE_SET, p1(2.0, 0.0));
    let dt = a.world().dt_s();
    // ArduPilot's labels; a body velocity rotated by q: yaw +90° (nose east), body
    // forward 1 m/s is east, i.e. NED (0, 1, 0), ENU (1, 0, 0).
    let h = std::f32::consts::FRAC_1_SQRT_2;
    let m = odo(
        F::MAV_FRAME_LOCAL_FRD,
        F::MAV_FRAME_BODY_FRD,
        [h, 0.0, 0.0, h],
        [10.0, 20.0, -5.0],
        [1.0, 0.0, 0.0],
    );
    a.on_message(&GCS, &m, 0, &mut out);
    a.step(0, &mut out);
    let e = a.world().observation().estimator;
    assert_eq!(e.aiding, Aiding::ExternalNav);
    assert!(
        (e.vel_enu_m_s - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-6,
        "{e:?}"
    );
    assert!(
        (e.pos_enu_m - Vector3::new(20.0 + dt, 10.0, 5.0)).norm() < 1e-5,
        "{e:?}"
    );
    assert!(out.iter().any(|m| matches!(m, MavMessage::STATUSTEXT(t)
        if t.text.to_str().unwrap() == "EKF3 IMU0 is using external nav data")));
    // PX4's labels: velocity already NED.
    let m = odo(
        F::MAV_FRAME_LOCAL_NED,
        F::MAV_FRAME_LOCAL_NED,
        [f32::NAN, 0.0, 0.0, 0.0],
        [1.0, 2.0, -3.0],
        [0.5, 0.0, 0.0],
    );
    a.on_message(&GCS, &m, 0, &mut out);
    a.step(0, &mut out);
    let e = a.world().observation().estimator;
    assert!(
        (e.vel_enu_m_s - Vector3::new(0.0, 0.5, 0.0)).norm() < 1e-6,
        "{e:?}"
    );
    assert_eq!(a.counters().extnav, 2);
    // Dropped: a global frame, a body velocity without a quaternion, NaN.
    for m in [
        odo(
            F::MAV_FRAME_GLOBAL,
            F::MAV_FRAME_LOCAL_NED,
            [1.0, 0.0, 0.0, 0.0],
            [0.0; 3],
            [0.0; 3],
        ),
        odo(
            F::MAV_FRAME_LOCAL_FRD,
            F::MAV_FRAME_BODY_FRD,
            [f32::NAN, 0.0, 0.0, 0.0],
            [0.0; 3],
            [0.0; 3],
        ),
        odo(
            F::MAV_FRAME_LOCAL_NED,
            F::MAV_FRAME_LOCAL_NED,
            [1.0, 0.0, 0.0, 0.0],
            [f32::NAN, 0.0, 0.0],
            [0.0; 3],
        ),
    ] {
        a.on_message(&GCS, &m, 0, &mut out);
    }
    assert_eq!(a.counters().extnav_rejected, 3);
    assert_eq!(a.counters().extnav, 2);
    // VISION_POSITION_ESTIMATE (+ VISION_SPEED_ESTIMATE): NED about home too.
    a.on_message(
        &GCS,
        &MavMessage::VISION_SPEED_ESTIMATE(dialect::VISION_SPEED_ESTIMATE_DATA {
            usec: 1,
            x: 0.0,
            y: 2.0,
            z: 0.0,
            covariance: [0.0; 9],
            reset_counter: 0,
        }),
        0,
        &mut out,
    );
    a.on_message(
        &GCS,
        &MavMessage::VISION_POSITION_ESTIMATE(dialect::VISION_POSITION_ESTIMATE_DATA {
            usec: 1,
            x: -7.0,
            y: 3.0,
            z: -1.0,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
            covariance: [0.0; 21],
            reset_counter: 0,
        }),
        0,
        &mut out,
    );
    a.step(0, &mut out);
    let e = a.world().observation().estimator;
    assert!(
        (e.pos_enu_m - Vector3::new(3.0 + 2.0 * dt, -7.0, 1.0)).norm() < 1e-5,
        "{e:?}"
    );
    assert_eq!(a.counters().extnav, 3);
}

#[test]
fn ekf_source_switch_changes_the_estimator_and_reports_once() {
    let mut a = ap(7);
    let (r, extra) = cmd(&mut a, C::MAV_CMD_SET_EKF_SOURCE_SET, p1(2.0, 0.0));
    assert_eq!(r, R::MAV_RESULT_ACCEPTED);
    assert_eq!(names(&extra), ["STATUSTEXT"]);
    assert_eq!(a.world().source(), Source::Inertial);
    let (_, again) = cmd(&mut a, C::MAV_CMD_SET_EKF_SOURCE_SET, p1(2.0, 0.0));
    assert!(again.is_empty(), "no news, no text");
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_SET_EKF_SOURCE_SET, p1(1.5, 0.0)).0,
        R::MAV_RESULT_DENIED
    );
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_SET_EKF_SOURCE_SET, p1(1.0, 0.0)).0,
        R::MAV_RESULT_ACCEPTED
    );
    assert_eq!(a.world().source(), Source::Gnss);
}

#[test]
fn auto_reaches_the_goal_and_the_outcome_is_reported_once() {
    let mut a = ap(8);
    cmd(&mut a, C::MAV_CMD_DO_SET_MODE, p1(1.0, 3.0));
    let out = steps(&mut a, 450);
    let texts: Vec<String> = out
        .iter()
        .filter_map(|m| match m {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap().to_owned()),
            _ => None,
        })
        .collect();
    assert_eq!(texts, ["SITL: outcome goal"]);
    let r = a.report();
    assert_eq!(r.outcome, Some(Outcome::Goal));
    assert_eq!(r.steps, 450);
    // Hovering after the outcome.
    assert_eq!(a.world().observation().truth.vel_enu_m_s.norm(), 0.0);
    assert!(
        r.max_true_deviation_m < 10.0,
        "nominal: {}",
        r.max_true_deviation_m
    );
}

#[test]
#[allow(deprecated)]
fn legacy_set_mode_is_obeyed_without_an_ack() {
    let mut a = ap(11);
    let mut out = Vec::new();
    let set = |n, flags| {
        MavMessage::SET_MODE(dialect::SET_MODE_DATA {
            custom_mode: n,
            target_system: 1,
            base_mode: flags,
        })
    };
    let custom = dialect::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    a.on_message(&GCS, &set(5, custom), 0, &mut out);
    assert_eq!(a.mode(), Mode::Loiter);
    a.on_message(&GCS, &set(6, dialect::MavModeFlag::empty()), 0, &mut out);
    a.on_message(&GCS, &set(99, custom), 0, &mut out);
    assert_eq!(a.mode(), Mode::Loiter);
    assert!(out.is_empty());
}

#[test]
fn commands_for_others_and_our_own_echo_are_ignored() {
    let mut a = ap(9);
    let mut out = Vec::new();
    let mut c = dialect::COMMAND_LONG_DATA {
        param1: 1.0,
        param2: 6.0,
        command: C::MAV_CMD_DO_SET_MODE,
        target_system: 2,
        target_component: 1,
        ..Default::default()
    };
    a.on_message(&GCS, &MavMessage::COMMAND_LONG(c.clone()), 0, &mut out);
    c.target_system = 1;
    a.on_message(
        &a.header(),
        &MavMessage::COMMAND_LONG(c.clone()),
        0,
        &mut out,
    );
    assert!(out.is_empty());
    assert_eq!(a.mode(), Mode::Guided);
    // Broadcast (0/0) is for us.
    c.target_system = 0;
    c.target_component = 0;
    a.on_message(&GCS, &MavMessage::COMMAND_LONG(c), 0, &mut out);
    assert_eq!(names(&out), ["COMMAND_ACK"]);
    assert_eq!(a.mode(), Mode::Rtl);
}
