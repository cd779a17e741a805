//! Unit tests of what a ground station or companion library asks for: the
//! parameter protocol, SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL /
//! REQUEST_MESSAGE as COMMAND_LONG and COMMAND_INT, AUTOPILOT_VERSION, the legacy
//! REQUEST_DATA_STREAM groups, and the ground-station streams.

use super::tests::{GCS, ap, cmd, names, odo, p1, steps};
use super::*;
use dialect::MavCmd as C;
use dialect::MavResult as R;
use mavlink::Message;

pub(super) fn request_list(a: &mut Autopilot, target_system: u8) -> Vec<MavMessage> {
    let msg = MavMessage::PARAM_REQUEST_LIST(dialect::PARAM_REQUEST_LIST_DATA {
        target_system,
        target_component: 1,
    });
    let mut out = Vec::new();
    a.on_message(&GCS, &msg, 0, &mut out);
    out
}

pub(super) fn read(a: &mut Autopilot, name: &str, index: i16) -> Vec<MavMessage> {
    let msg = MavMessage::PARAM_REQUEST_READ(dialect::PARAM_REQUEST_READ_DATA {
        param_index: index,
        target_system: 1,
        target_component: 1,
        param_id: name_bytes(name).into(),
    });
    let mut out = Vec::new();
    a.on_message(&GCS, &msg, 0, &mut out);
    out
}

pub(super) fn set(a: &mut Autopilot, name: &str, value: f32) -> Vec<MavMessage> {
    let msg = MavMessage::PARAM_SET(dialect::PARAM_SET_DATA {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: name_bytes(name).into(),
        param_type: dialect::MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    let mut out = Vec::new();
    a.on_message(&GCS, &msg, 0, &mut out);
    out
}

fn name_bytes(name: &str) -> [u8; 16] {
    let mut b = [0u8; 16];
    b[..name.len()].copy_from_slice(name.as_bytes());
    b
}

/// (name, value, type, count, index) of each PARAM_VALUE in `v`.
pub(super) fn values(v: &[MavMessage]) -> Vec<(String, f32, dialect::MavParamType, u16, u16)> {
    v.iter()
        .map(|m| match m {
            MavMessage::PARAM_VALUE(p) => (
                p.param_id.to_str().unwrap().to_owned(),
                p.param_value,
                p.param_type,
                p.param_count,
                p.param_index,
            ),
            other => panic!("not a PARAM_VALUE: {}", other.message_name()),
        })
        .collect()
}

fn cmd_int(a: &mut Autopilot, c: C, p: [f32; 2]) -> (dialect::MavResult, Vec<MavMessage>) {
    let msg = MavMessage::COMMAND_INT(dialect::COMMAND_INT_DATA {
        param1: p[0],
        param2: p[1],
        param3: 0.0,
        param4: 0.0,
        x: 0,
        y: 0,
        z: 0.0,
        command: c,
        target_system: 1,
        target_component: 1,
        frame: dialect::MavFrame::MAV_FRAME_GLOBAL,
        current: 0,
        autocontinue: 0,
    });
    let mut out = Vec::new();
    a.on_message(&GCS, &msg, 0, &mut out);
    let MavMessage::COMMAND_ACK(ack) = out.remove(0) else {
        panic!("first reply is not an ack")
    };
    assert_eq!((ack.command, ack.target_system), (c, 255));
    (ack.result, out)
}

#[test]
fn param_list_numbers_every_parameter_with_the_count() {
    let mut a = ap(20);
    let v = values(&request_list(&mut a, 1));
    let n = a.params().len();
    assert!(n >= 20, "{n}");
    assert_eq!(v.len(), n);
    for (i, (name, value, _, count, index)) in v.iter().enumerate() {
        assert_eq!((usize::from(*count), usize::from(*index)), (n, i));
        assert_eq!(a.params().get(name), Some(*value));
    }
    let got: Vec<&str> = v.iter().map(|p| p.0.as_str()).collect();
    for want in [
        "EK3_SRC1_POSXY",
        "EK3_SRC2_POSXY",
        "EK3_SRC2_VELXY",
        "EK3_SRC2_POSZ",
        "EK3_SRC2_VELZ",
        "EK3_SRC2_YAW",
        "EK3_SRC_OPTIONS",
        "VISO_TYPE",
        "GPS_TYPE",
        "AHRS_EKF_TYPE",
    ] {
        assert!(got.contains(&want), "{want} missing");
    }
    // Broadcast is ours too; another system's request is not.
    assert_eq!(request_list(&mut a, 0).len(), n);
    assert!(request_list(&mut a, 2).is_empty());
}

#[test]
fn the_table_starts_as_a_vehicle_configured_for_extnav() {
    let a = ap(21);
    let p = a.params();
    let want = [
        ("EK3_SRC1_POSXY", 3.0),
        ("EK3_SRC1_VELXY", 3.0),
        ("EK3_SRC1_POSZ", 1.0),
        ("EK3_SRC1_VELZ", 3.0),
        ("EK3_SRC1_YAW", 1.0),
        ("EK3_SRC2_POSXY", 6.0),
        ("EK3_SRC2_VELXY", 6.0),
        ("EK3_SRC2_POSZ", 1.0),
        ("EK3_SRC2_VELZ", 0.0),
        ("EK3_SRC2_YAW", 1.0),
        ("EK3_SRC_OPTIONS", 0.0),
        ("VISO_TYPE", 1.0),
        ("AHRS_EKF_TYPE", 3.0),
        ("EK3_ENABLE", 1.0),
        ("GPS_TYPE", 1.0),
        ("SYSID_THISMAV", 1.0),
    ];
    for (name, v) in want {
        assert_eq!(p.get(name), Some(v), "{name}");
    }
}

#[test]
fn param_read_by_name_and_by_index_and_unknown_gets_nothing() {
    let mut a = ap(22);
    let n = u16::try_from(a.params().len()).unwrap();
    let by_name = values(&read(&mut a, "EK3_SRC2_POSXY", -1));
    assert_eq!(
        by_name,
        [(
            "EK3_SRC2_POSXY".to_owned(),
            6.0,
            dialect::MavParamType::MAV_PARAM_TYPE_INT8,
            n,
            u16::MAX
        )],
        "a read by name answers index −1, as ArduPilot"
    );
    // By index: the name is ignored, the index comes back.
    let third = a.params().iter().nth(3).unwrap().clone();
    let by_index = values(&read(&mut a, "IGNORED", 3));
    assert_eq!(
        by_index,
        [(third.name.to_owned(), third.value, third.ty.mav(), n, 3)]
    );
    assert!(read(&mut a, "NO_SUCH_PARAM", -1).is_empty());
    assert!(read(&mut a, "", i16::try_from(n).unwrap()).is_empty());
}

#[test]
fn param_set_echoes_the_stored_value_and_keeps_it() {
    let mut a = ap(23);
    let n = u16::try_from(a.params().len()).unwrap();
    // The readiness check's wrong setting: no position source in set 2.
    let echo = values(&set(&mut a, "EK3_SRC2_POSXY", 0.0));
    assert_eq!(
        echo,
        [(
            "EK3_SRC2_POSXY".to_owned(),
            0.0,
            dialect::MavParamType::MAV_PARAM_TYPE_INT8,
            n,
            u16::MAX
        )]
    );
    assert_eq!(values(&read(&mut a, "EK3_SRC2_POSXY", -1))[0].1, 0.0);
    // Kept across ticks, and in the list.
    steps(&mut a, 3);
    let listed = values(&request_list(&mut a, 1));
    assert!(listed.iter().any(|p| p.0 == "EK3_SRC2_POSXY" && p.1 == 0.0));
    // An integer parameter stores the rounded value; a float as given.
    assert_eq!(values(&set(&mut a, "EK3_SRC_OPTIONS", 1.4))[0].1, 1.0);
    assert_eq!(values(&set(&mut a, "VISO_POS_X", 0.125))[0].1, 0.125);
    // NaN is refused: the old value comes back.
    assert_eq!(values(&set(&mut a, "VISO_TYPE", f32::NAN))[0].1, 1.0);
    // Unknown: no answer, nothing added.
    assert!(set(&mut a, "NO_SUCH_PARAM", 1.0).is_empty());
    assert_eq!(a.params().len(), usize::from(n));
    assert_eq!(a.params().get("NO_SUCH_PARAM"), None);
}

#[test]
fn autopilot_version_on_request_long_int_and_capabilities_command() {
    let mut a = ap(24);
    let caps = |v: &[MavMessage]| match v {
        [MavMessage::AUTOPILOT_VERSION(d)] => d.capabilities.bits(),
        other => panic!("{:?}", names(other)),
    };
    let (r, v) = cmd(&mut a, C::MAV_CMD_REQUEST_MESSAGE, p1(148.0, 0.0));
    assert_eq!(r, R::MAV_RESULT_ACCEPTED);
    assert_eq!(caps(&v), messages::CAPABILITIES);
    let (r, v) = cmd_int(&mut a, C::MAV_CMD_REQUEST_MESSAGE, [148.0, 0.0]);
    assert_eq!(
        (r, caps(&v)),
        (R::MAV_RESULT_ACCEPTED, messages::CAPABILITIES)
    );
    #[allow(deprecated)]
    let (r, v) = cmd(
        &mut a,
        C::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        p1(1.0, 0.0),
    );
    assert_eq!(
        (r, caps(&v)),
        (R::MAV_RESULT_ACCEPTED, messages::CAPABILITIES)
    );
    use dialect::MavProtocolCapability as P;
    let c = P::from_bits_retain(messages::CAPABILITIES);
    for want in [
        P::MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        P::MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        P::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
        P::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
    ] {
        assert!(c.contains(want), "{want:?}");
    }
    assert!(
        !c.contains(P::MAV_PROTOCOL_CAPABILITY_FTP),
        "no FTP is served"
    );
}

#[test]
fn ground_station_streams_start_with_an_ack_and_follow_their_interval() {
    let mut a = ap(25);
    assert!(steps(&mut a, 2).is_empty(), "nothing streams unasked");
    let ids = [
        (245.0, "EXTENDED_SYS_STATE"),
        (147.0, "BATTERY_STATUS"),
        (74.0, "VFR_HUD"),
        (32.0, "LOCAL_POSITION_NED"),
    ];
    for (id, name) in ids {
        let (r, now) = cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(id, 4e5));
        assert_eq!((r, names(&now)), (R::MAV_RESULT_ACCEPTED, vec![name]));
    }
    // As COMMAND_INT too (MAVSDK may send either).
    let (r, now) = cmd_int(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, [31.0, 4e5]);
    assert_eq!(
        (r, names(&now)),
        (R::MAV_RESULT_ACCEPTED, vec!["ATTITUDE_QUATERNION"])
    );
    // 0.4 s = every other 0.2 s tick, in the STREAMS order; the quaternion per
    // IMU sample (every 20th of the 20 ms samples), before the per-tick streams.
    let two = steps(&mut a, 2);
    assert_eq!(
        names(&two),
        [
            "ATTITUDE_QUATERNION",
            "EXTENDED_SYS_STATE",
            "BATTERY_STATUS",
            "VFR_HUD",
            "LOCAL_POSITION_NED"
        ]
    );
    // GET_MESSAGE_INTERVAL: the interval, −1 when not streaming.
    let interval = |a: &mut Autopilot, id: f32| {
        #[allow(deprecated)]
        let (r, v) = cmd(a, C::MAV_CMD_GET_MESSAGE_INTERVAL, p1(id, 0.0));
        match (r, v.as_slice()) {
            (R::MAV_RESULT_ACCEPTED, [MavMessage::MESSAGE_INTERVAL(m)]) => {
                assert_eq!(f32::from(m.message_id), id);
                m.interval_us
            }
            other => panic!("{other:?}"),
        }
    };
    assert_eq!(interval(&mut a, 245.0), 400_000);
    assert_eq!(interval(&mut a, 33.0), -1);
    assert_eq!(interval(&mut a, 0.0), 1_000_000);
    #[allow(deprecated)]
    let unknown = cmd(&mut a, C::MAV_CMD_GET_MESSAGE_INTERVAL, p1(65.0, 0.0)).0;
    assert_eq!(unknown, R::MAV_RESULT_FAILED);
    // Stopped with −1.
    for (id, _) in ids {
        cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(id, -1.0));
    }
    cmd(&mut a, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(31.0, -1.0));
    assert!(steps(&mut a, 3).is_empty());
}

#[test]
fn requested_messages_agree_with_the_monitor_streams() {
    let mut a = ap(26);
    steps(&mut a, 5);
    let one = |a: &mut Autopilot, id: f32| {
        let (r, v) = cmd(a, C::MAV_CMD_REQUEST_MESSAGE, p1(id, 0.0));
        assert_eq!(r, R::MAV_RESULT_ACCEPTED);
        v.into_iter().next().unwrap()
    };
    let (
        MavMessage::GLOBAL_POSITION_INT(g),
        MavMessage::LOCAL_POSITION_NED(l),
        MavMessage::VFR_HUD(h),
        MavMessage::ATTITUDE(att),
        MavMessage::ATTITUDE_QUATERNION(q),
        MavMessage::EXTENDED_SYS_STATE(e),
        MavMessage::BATTERY_STATUS(b),
    ) = (
        one(&mut a, 33.0),
        one(&mut a, 32.0),
        one(&mut a, 74.0),
        one(&mut a, 30.0),
        one(&mut a, 31.0),
        one(&mut a, 245.0),
        one(&mut a, 147.0),
    )
    else {
        panic!("wrong messages")
    };
    // Local NED about home = the global estimate's relative altitude and velocity.
    assert!((f64::from(-l.z) - f64::from(g.relative_alt) * 1e-3).abs() < 1e-3);
    assert!((f64::from(l.vx) - f64::from(g.vx) * 1e-2).abs() < 6e-3);
    assert!((f64::from(l.vz) - f64::from(g.vz) * 1e-2).abs() < 6e-3);
    assert!((f64::from(h.alt) - f64::from(g.alt) * 1e-3).abs() < 1e-2);
    assert!((f64::from(h.climb) + f64::from(l.vz)).abs() < 1e-6);
    // The quaternion is ATTITUDE's roll, pitch, yaw.
    let uq = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        f64::from(q.q1),
        f64::from(q.q2),
        f64::from(q.q3),
        f64::from(q.q4),
    ));
    let (r, p, y) = uq.euler_angles();
    assert!((r - f64::from(att.roll)).abs() < 1e-5);
    assert!((p - f64::from(att.pitch)).abs() < 1e-5);
    assert!((y - f64::from(att.yaw)).abs() < 1e-5);
    let hdg = f64::from(att.yaw).to_degrees().rem_euclid(360.0);
    assert!((f64::from(h.heading) - hdg.floor()).abs() < 1e-9);
    // Hovering armed at the start: in the air; the 4S pack.
    assert_eq!(
        e.landed_state,
        dialect::MavLandedState::MAV_LANDED_STATE_IN_AIR
    );
    assert_eq!(&b.voltages[..5], &[4000, 4000, 4000, 4000, u16::MAX]);
}

#[test]
fn landed_state_follows_land_to_the_ground() {
    let mut a = ap(27);
    let landed = |a: &mut Autopilot| match cmd(a, C::MAV_CMD_REQUEST_MESSAGE, p1(245.0, 0.0))
        .1
        .as_slice()
    {
        [MavMessage::EXTENDED_SYS_STATE(e)] => e.landed_state,
        other => panic!("{:?}", names(other)),
    };
    use dialect::MavLandedState as L;
    assert_eq!(landed(&mut a), L::MAV_LANDED_STATE_IN_AIR);
    assert_eq!(
        cmd(&mut a, C::MAV_CMD_DO_SET_MODE, p1(1.0, 9.0)).0,
        R::MAV_RESULT_ACCEPTED
    );
    assert_eq!(landed(&mut a), L::MAV_LANDED_STATE_LANDING);
    for _ in 0..2000 {
        if !a.armed() {
            break;
        }
        steps(&mut a, 1);
    }
    assert!(!a.armed(), "LAND disarms on the ground");
    assert_eq!(landed(&mut a), L::MAV_LANDED_STATE_ON_GROUND);
}

#[test]
#[allow(deprecated)]
fn legacy_groups_carry_the_ground_station_streams() {
    let mut a = ap(28);
    let rds = |id, start| {
        MavMessage::REQUEST_DATA_STREAM(dialect::REQUEST_DATA_STREAM_DATA {
            req_message_rate: 5,
            target_system: 1,
            target_component: 1,
            req_stream_id: id,
            start_stop: start,
        })
    };
    use dialect::MavDataStream as D;
    let mut out = Vec::new();
    for id in [
        D::MAV_DATA_STREAM_POSITION,
        D::MAV_DATA_STREAM_EXTRA2,
        D::MAV_DATA_STREAM_EXTRA3,
    ] {
        a.on_message(&GCS, &rds(id, 1), 0, &mut out);
    }
    assert_eq!(
        names(&out),
        [
            "ADSB_VEHICLE",
            "LOCAL_POSITION_NED",
            "GLOBAL_POSITION_INT",
            "VFR_HUD",
            "EKF_STATUS_REPORT",
            "BATTERY_STATUS"
        ]
    );
    // 5 Hz = every 0.2 s tick.
    assert_eq!(steps(&mut a, 1).len(), 6);
    // start_stop 2 is not a request (ignored, as ArduPilot); 0 stops.
    let mut out = Vec::new();
    a.on_message(&GCS, &rds(D::MAV_DATA_STREAM_EXTRA2, 2), 0, &mut out);
    assert!(out.is_empty());
    assert_eq!(steps(&mut a, 1).len(), 6);
    for id in [
        D::MAV_DATA_STREAM_POSITION,
        D::MAV_DATA_STREAM_EXTRA2,
        D::MAV_DATA_STREAM_EXTRA3,
    ] {
        a.on_message(&GCS, &rds(id, 0), 0, &mut out);
    }
    assert!(steps(&mut a, 2).is_empty());
}

#[test]
fn a_vehicle_not_configured_for_extnav_dead_reckons_in_source_set_2() {
    use dialect::MavFrame as F;
    for (name, wrong) in [("EK3_SRC2_POSXY", 0.0), ("VISO_TYPE", 0.0)] {
        let mut a = ap(29);
        set(&mut a, name, wrong);
        cmd(&mut a, C::MAV_CMD_SET_EKF_SOURCE_SET, p1(2.0, 0.0));
        let estimate = || {
            odo(
                F::MAV_FRAME_LOCAL_FRD,
                F::MAV_FRAME_BODY_FRD,
                [1.0, 0.0, 0.0, 0.0],
                [10.0, 20.0, -5.0],
                [0.0, 0.0, 0.0],
            )
        };
        let mut out = Vec::new();
        a.on_message(&GCS, &estimate(), 0, &mut out);
        a.step(0, &mut out);
        let c = a.counters();
        assert_eq!((c.extnav, c.extnav_ignored), (0, 1), "{name}");
        assert_eq!(
            a.world().observation().estimator.aiding,
            crate::world::Aiding::DeadReckoning,
            "{name} = {wrong}: the switch leaves nothing to navigate on"
        );
        // Configured again: the next estimate is fused.
        set(&mut a, "EK3_SRC2_POSXY", 6.0);
        set(&mut a, "VISO_TYPE", 1.0);
        a.on_message(&GCS, &estimate(), 0, &mut out);
        a.step(0, &mut out);
        assert_eq!(a.counters().extnav, 1, "{name}");
        assert_eq!(
            a.world().observation().estimator.aiding,
            crate::world::Aiding::ExternalNav
        );
    }
}

#[test]
fn sys_status_says_what_a_ground_station_checks() {
    use dialect::MavFrame as F;
    use dialect::MavSysStatusSensor as S;
    let status = |a: &mut Autopilot| match cmd(a, C::MAV_CMD_REQUEST_MESSAGE, p1(1.0, 0.0))
        .1
        .as_slice()
    {
        [MavMessage::SYS_STATUS(s)] => (
            s.onboard_control_sensors_present,
            s.onboard_control_sensors_enabled,
            s.onboard_control_sensors_health,
            s.voltage_battery,
        ),
        other => panic!("{:?}", names(other)),
    };
    let mut a = ap(30);
    let (present, enabled, health, mv) = status(&mut a);
    assert_eq!(present, enabled);
    for f in [
        S::MAV_SYS_STATUS_SENSOR_3D_GYRO,
        S::MAV_SYS_STATUS_SENSOR_3D_ACCEL,
        S::MAV_SYS_STATUS_SENSOR_GPS,
        S::MAV_SYS_STATUS_AHRS,
        S::MAV_SYS_STATUS_SENSOR_BATTERY,
        S::MAV_SYS_STATUS_PREARM_CHECK,
        S::MAV_SYS_STATUS_SENSOR_VISION_POSITION,
    ] {
        assert!(present.contains(f), "{f:?} present");
    }
    assert!(
        !present.contains(S::MAV_SYS_STATUS_SENSOR_3D_MAG),
        "no magnetometer"
    );
    assert!(health.contains(S::MAV_SYS_STATUS_SENSOR_GPS), "a 3-D fix");
    assert!(
        !health.contains(S::MAV_SYS_STATUS_SENSOR_VISION_POSITION),
        "ExternalNav configured, not fused yet"
    );
    assert_eq!(mv, 16_000);
    // Fusing the companion's estimate in source set 2: VISION_POSITION healthy.
    cmd(&mut a, C::MAV_CMD_SET_EKF_SOURCE_SET, p1(2.0, 0.0));
    let m = odo(
        F::MAV_FRAME_LOCAL_FRD,
        F::MAV_FRAME_BODY_FRD,
        [1.0, 0.0, 0.0, 0.0],
        [10.0, 20.0, -5.0],
        [0.0, 0.0, 0.0],
    );
    a.on_message(&GCS, &m, 0, &mut Vec::new());
    steps(&mut a, 1);
    let (_, _, health, _) = status(&mut a);
    assert!(health.contains(S::MAV_SYS_STATUS_SENSOR_VISION_POSITION));
    // VISO_TYPE = 0: no ExternalNav backend at all.
    set(&mut a, "VISO_TYPE", 0.0);
    let (present, _, _, _) = status(&mut a);
    assert!(!present.contains(S::MAV_SYS_STATUS_SENSOR_VISION_POSITION));
}
