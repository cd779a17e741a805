//! Unit tests of the autopilot as PX4: HEARTBEAT and DO_SET_MODE in PX4's
//! encoding, the default streams, the parameter protocol in PX4's names, types and
//! bytewise encoding, and EKF2's fusion rules (EKF2_GPS_CTRL, EKF2_EV_CTRL, the
//! external-vision rate, EKF2_NOAID_TOUT). The ArduPilot side of each difference
//! is checked here too: it stays as it was.

use super::px4::{auto_sub_mode as S, main_mode as M};
use super::tests::{GCS, ap, cmd, names, odo, p1, steps};
use super::tests_gcs::{read, request_list, values};
use super::*;
use crate::scenario::Scenario;
use dialect::MavCmd as C;
use dialect::MavParamType as T;
use dialect::MavResult as R;

fn px4(seed: u64) -> Autopilot {
    let w = World::new(&Scenario::paper().unwrap(), None, seed).unwrap();
    Autopilot::of_kind(AutopilotKind::Px4, w, 1, 1)
}

/// PARAM_SET `name` with `wire` in the float field, typed `ty` by the client.
fn set_wire(a: &mut Autopilot, name: &str, wire: f32, ty: T) -> Vec<MavMessage> {
    let mut id = [0u8; 16];
    id[..name.len()].copy_from_slice(name.as_bytes());
    let msg = MavMessage::PARAM_SET(dialect::PARAM_SET_DATA {
        param_value: wire,
        target_system: 1,
        target_component: 1,
        param_id: id.into(),
        param_type: ty,
    });
    let mut out = Vec::new();
    a.on_message(&GCS, &msg, 0, &mut out);
    out
}

/// PARAM_SET of an INT32 as PX4's clients send it: the integer's bits.
fn set_int(a: &mut Autopilot, name: &str, v: i32) -> Vec<MavMessage> {
    set_wire(a, name, f32::from_bits(v as u32), T::MAV_PARAM_TYPE_INT32)
}

fn text_of(m: &MavMessage) -> Option<String> {
    match m {
        MavMessage::STATUSTEXT(t) => t.text.to_str().ok().map(str::to_owned),
        _ => None,
    }
}

fn heartbeat_of(a: &Autopilot) -> dialect::HEARTBEAT_DATA {
    let MavMessage::HEARTBEAT(hb) = a.heartbeat() else {
        panic!()
    };
    hb
}

#[test]
fn px4_heartbeat_says_px4_quadrotor_offboard_armed() {
    use dialect::MavModeFlag as F;
    let a = px4(1);
    let hb = heartbeat_of(&a);
    assert_eq!(hb.autopilot, dialect::MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(hb.mavtype, dialect::MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(hb.custom_mode, 6 << 16, "OFFBOARD");
    assert_eq!(
        hb.base_mode,
        F::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | F::MAV_MODE_FLAG_SAFETY_ARMED
            | F::MAV_MODE_FLAG_AUTO_ENABLED
            | F::MAV_MODE_FLAG_STABILIZE_ENABLED
            | F::MAV_MODE_FLAG_GUIDED_ENABLED
    );
    assert_eq!(a.report().autopilot.mode_name(a.mode()), "OFFBOARD");
    let hb = heartbeat_of(&ap(1));
    assert_eq!(
        (hb.autopilot, hb.custom_mode),
        (dialect::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 4)
    );
}

#[test]
fn px4_do_set_mode_takes_main_and_sub_modes() {
    let mut a = px4(2);
    let m = |main: u8, sub: u8| [1.0, f32::from(main), f32::from(sub), 0.0, 0.0, 0.0, 0.0];
    let (r, _) = cmd(&mut a, C::MAV_CMD_DO_SET_MODE, m(M::AUTO, S::LOITER));
    assert_eq!((r, a.mode()), (R::MAV_RESULT_ACCEPTED, Mode::Loiter));
    assert_eq!(heartbeat_of(&a).custom_mode, 4 << 16 | 3 << 24);
    for (main, sub, mode) in [
        (M::AUTO, S::RTL, Mode::Rtl),
        (M::AUTO, S::LAND, Mode::Land),
        (M::AUTO, S::MISSION, Mode::Auto),
        (M::POSCTL, 0, Mode::Brake),
        (M::OFFBOARD, 0, Mode::Guided),
    ] {
        let (r, _) = cmd(&mut a, C::MAV_CMD_DO_SET_MODE, m(main, sub));
        assert_eq!(
            (r, a.mode()),
            (R::MAV_RESULT_ACCEPTED, mode),
            "{main}.{sub}"
        );
    }
    // PX4 modes the SITL does not fly, and ArduCopter's LOITER number (5 = ACRO).
    for (main, sub) in [(M::MANUAL, 0), (M::ALTCTL, 0), (M::STABILIZED, 0), (5, 0)] {
        let (r, _) = cmd(&mut a, C::MAV_CMD_DO_SET_MODE, m(main, sub));
        assert_eq!(r, R::MAV_RESULT_TEMPORARILY_REJECTED, "{main}.{sub}");
    }
    let (r, _) = cmd(&mut a, C::MAV_CMD_DO_SET_MODE, m(M::AUTO, S::TAKEOFF));
    assert_eq!(r, R::MAV_RESULT_TEMPORARILY_REJECTED);
    let (r, _) = cmd(
        &mut a,
        C::MAV_CMD_DO_SET_MODE,
        [0.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!((r, a.mode()), (R::MAV_RESULT_DENIED, Mode::Guided));
    // PX4 has no EKF source sets.
    let (r, _) = cmd(&mut a, C::MAV_CMD_SET_EKF_SOURCE_SET, p1(2.0, 0.0));
    assert_eq!(r, R::MAV_RESULT_UNSUPPORTED);
}

#[test]
fn px4_streams_without_being_asked_at_normal_mode_rates() {
    let mut a = px4(3);
    let out = steps(&mut a, 10); // 1.2 s to 3.0 s since boot
    let n = |id: &str| names(&out).iter().filter(|&&m| m == id).count();
    assert_eq!(n("GPS_RAW_INT"), 10, "5 Hz on 0.2 s ticks");
    assert_eq!(n("GLOBAL_POSITION_INT"), 10);
    assert_eq!(n("SYS_STATUS"), 3, "1 Hz: at 1.2, 2.0 and 3.0 s");
    assert_eq!(n("LOCAL_POSITION_NED"), 3);
    assert_eq!(n("ESTIMATOR_STATUS"), 2, "0.5 Hz: due at 1.0 and 3.0 s");
    assert_eq!(n("HOME_POSITION"), 2);
    for id in [
        "ALTITUDE",
        "EXTENDED_SYS_STATE",
        "BATTERY_STATUS",
        "VFR_HUD",
        "ADSB_VEHICLE",
        "SCALED_PRESSURE",
    ] {
        assert!(n(id) >= 1, "{id}");
    }
    // ATTITUDE at 15 Hz and ATTITUDE_QUATERNION at 10 Hz on the 50 Hz samples.
    assert!((24..=31).contains(&n("ATTITUDE")), "{}", n("ATTITUDE"));
    assert_eq!(n("ATTITUDE_QUATERNION"), 21, "due at 1.0, 1.1, …, 3.0 s");
    for id in ["HIGHRES_IMU", "EKF_STATUS_REPORT", "SIM_STATE"] {
        assert_eq!(n(id), 0, "{id} is not a default stream");
    }
    // As ArduPilot nothing streams unasked, and PX4's messages are unknown.
    let mut b = ap(3);
    assert!(steps(&mut b, 10).is_empty());
    for id in [230.0, 141.0] {
        let (r, _) = cmd(&mut b, C::MAV_CMD_SET_MESSAGE_INTERVAL, p1(id, 1e5));
        assert_eq!(r, R::MAV_RESULT_DENIED, "{id}");
        let (r, _) = cmd(&mut b, C::MAV_CMD_REQUEST_MESSAGE, p1(id, 0.0));
        assert_eq!(r, R::MAV_RESULT_DENIED, "{id}");
    }
}

#[test]
fn px4_parameters_have_px4s_names_types_and_bytewise_values() {
    let mut a = px4(4);
    let list = values(&request_list(&mut a, 1));
    assert_eq!(list.len(), a.params().len());
    for (i, (name, _, ty, count, index)) in list.iter().enumerate() {
        assert!(
            matches!(ty, T::MAV_PARAM_TYPE_INT32 | T::MAV_PARAM_TYPE_REAL32),
            "{name}"
        );
        assert_eq!((*count as usize, *index as usize), (list.len(), i));
    }
    let mut bits = |name: &str| {
        let v = values(&read(&mut a, name, -1));
        assert_eq!(v.len(), 1, "{name}");
        (v[0].1.to_bits() as i32, v[0].2)
    };
    assert_eq!(bits("EKF2_GPS_CTRL"), (7, T::MAV_PARAM_TYPE_INT32));
    assert_eq!(bits("EKF2_EV_CTRL"), (5, T::MAV_PARAM_TYPE_INT32));
    assert_eq!(bits("EKF2_HGT_REF"), (0, T::MAV_PARAM_TYPE_INT32));
    assert_eq!(
        bits("EKF2_NOAID_TOUT"),
        (5_000_000, T::MAV_PARAM_TYPE_INT32)
    );
    assert_eq!(bits("COM_POS_FS_DELAY"), (1, T::MAV_PARAM_TYPE_INT32));
    let v = values(&read(&mut a, "EKF2_EVP_NOISE", -1));
    assert_eq!((v[0].1, v[0].2), (0.1, T::MAV_PARAM_TYPE_REAL32));
    // PARAM_SET: an INT32's bits, echoed bytewise and kept; a REAL32 as a float.
    let echo = values(&set_int(&mut a, "EKF2_NOAID_TOUT", 2_000_000));
    assert_eq!((echo[0].1.to_bits(), echo[0].4), (2_000_000, u16::MAX));
    assert_eq!(a.params().get("EKF2_NOAID_TOUT"), Some(2e6));
    let echo = values(&set_wire(
        &mut a,
        "EKF2_EVV_NOISE",
        0.3,
        T::MAV_PARAM_TYPE_REAL32,
    ));
    assert_eq!(echo[0].1, 0.3);
    // A C-cast 7.0 to an INT32 is read bytewise, as PX4 reads it (0x40E00000).
    set_wire(&mut a, "EKF2_EV_CTRL", 7.0, T::MAV_PARAM_TYPE_REAL32);
    assert_eq!(a.params().get("EKF2_EV_CTRL"), Some(0x40E0_0000_u32 as f32));
    assert!(
        set_int(&mut a, "EK3_SRC2_POSXY", 0).is_empty(),
        "ArduPilot's name"
    );
}

/// ODOMETRY (PX4's labels: pose LOCAL_NED, velocity LOCAL_NED) of the true
/// position shifted `north_m`, zero velocity.
fn odometry_shifted(a: &Autopilot, north_m: f64) -> MavMessage {
    use dialect::MavFrame as F;
    let p = a.world().observation().truth.pos_enu_m;
    let ned = [(p.y + north_m) as f32, p.x as f32, -p.z as f32];
    odo(
        F::MAV_FRAME_LOCAL_NED,
        F::MAV_FRAME_LOCAL_NED,
        [1.0, 0.0, 0.0, 0.0],
        ned,
        [0.0; 3],
    )
}

/// `ticks` ticks with `per_tick` ODOMETRY messages before each (0.2 s ticks:
/// 6 per tick is 30 Hz, 1 is 5 Hz).
fn fly_with_odometry(a: &mut Autopilot, ticks: usize, per_tick: usize) -> Vec<MavMessage> {
    let mut out = Vec::new();
    for _ in 0..ticks {
        for _ in 0..per_tick {
            let m = odometry_shifted(a, 30.0);
            a.on_message(&GCS, &m, 0, &mut out);
        }
        a.step(0, &mut out);
    }
    out
}

#[test]
fn gnss_off_by_ekf2_gps_ctrl_and_odometry_at_30_hz_is_followed() {
    let mut a = px4(5);
    assert_eq!(a.world().source(), Source::Gnss);
    set_int(&mut a, "EKF2_GPS_CTRL", 0);
    assert_eq!(a.world().source(), Source::Inertial);
    let out = fly_with_odometry(&mut a, 10, 6);
    let obs = a.world().observation();
    assert_eq!(obs.estimator.aiding, Aiding::ExternalNav);
    let want = obs.truth.pos_enu_m + Vector3::new(0.0, 30.0, 0.0);
    let off = (obs.estimator.pos_enu_m - want).norm();
    assert!(off < 0.5, "the estimate follows ODOMETRY: {off} m off");
    let c = a.counters();
    assert!(c.extnav >= 40 && c.extnav_slow <= 20, "{c:?}");
    let texts: Vec<String> = out.iter().filter_map(text_of).collect();
    assert!(
        texts
            .iter()
            .any(|t| t == "SITL: EKF2 fusing external vision"),
        "{texts:?}"
    );
    // GNSS back on: the source is GNSS again.
    set_int(&mut a, "EKF2_GPS_CTRL", 7);
    assert_eq!(a.world().source(), Source::Gnss);
}

#[test]
fn odometry_at_5_hz_is_not_fused_nor_without_ekf2_ev_ctrl() {
    let mut a = px4(6);
    set_int(&mut a, "EKF2_GPS_CTRL", 0);
    fly_with_odometry(&mut a, 10, 1);
    let c = a.counters();
    assert_eq!((c.extnav, c.extnav_slow), (0, 10));
    assert_eq!(
        a.world().observation().estimator.aiding,
        Aiding::DeadReckoning
    );
    // 30 Hz but EKF2_EV_CTRL without the horizontal-position bit (velocity only).
    let mut b = px4(6);
    set_int(&mut b, "EKF2_GPS_CTRL", 0);
    set_int(&mut b, "EKF2_EV_CTRL", 4);
    fly_with_odometry(&mut b, 10, 6);
    let c = b.counters();
    assert_eq!(c.extnav, 0);
    assert!(c.extnav_ignored >= 40, "{c:?}");
    assert_eq!(
        b.world().observation().estimator.aiding,
        Aiding::DeadReckoning
    );
}

/// ESTIMATOR_STATUS flags now.
fn estimator_flags(a: &Autopilot) -> dialect::EstimatorStatusFlags {
    match a.message(messages::ids::ESTIMATOR_STATUS, 0).first() {
        Some(MavMessage::ESTIMATOR_STATUS(e)) => e.flags,
        _ => panic!("no ESTIMATOR_STATUS"),
    }
}

#[test]
fn without_aiding_the_position_is_invalid_after_ekf2_noaid_tout() {
    use dialect::EstimatorStatusFlags as F;
    let mut a = px4(7);
    steps(&mut a, 2);
    assert!(estimator_flags(&a).contains(F::ESTIMATOR_POS_HORIZ_ABS));
    let t0 = a.world().observation().t_s;
    set_int(&mut a, "EKF2_GPS_CTRL", 0);
    let mut texts = Vec::new();
    loop {
        let out = steps(&mut a, 1);
        let t = a.world().observation().t_s - t0;
        texts.extend(out.iter().filter_map(text_of));
        let has_gpi = names(&out).contains(&"GLOBAL_POSITION_INT");
        if t <= 5.0 - 1e-9 {
            assert!(a.position_valid() && has_gpi, "dead reckoning at {t} s");
            let f = estimator_flags(&a);
            assert!(
                f.contains(F::ESTIMATOR_POS_HORIZ_REL) && !f.contains(F::ESTIMATOR_POS_HORIZ_ABS)
            );
        } else if t > 5.0 + 1e-9 {
            assert!(!a.position_valid() && !has_gpi, "invalid at {t} s");
            let f = estimator_flags(&a);
            assert!(!f.intersects(F::ESTIMATOR_POS_HORIZ_REL | F::ESTIMATOR_VELOCITY_HORIZ));
            assert!(f.contains(F::ESTIMATOR_CONST_POS_MODE));
            if t > 6.0 {
                break;
            }
        }
    }
    assert!(
        texts.iter().any(|t| t.contains("position invalid")),
        "{texts:?}"
    );
    // GNSS fused again: valid at the next tick.
    set_int(&mut a, "EKF2_GPS_CTRL", 7);
    let out = steps(&mut a, 1);
    assert!(a.position_valid() && names(&out).contains(&"GLOBAL_POSITION_INT"));
    // A shorter EKF2_NOAID_TOUT is obeyed.
    let mut b = px4(7);
    set_int(&mut b, "EKF2_NOAID_TOUT", 1_000_000);
    set_int(&mut b, "EKF2_GPS_CTRL", 0);
    steps(&mut b, 4);
    assert!(b.position_valid());
    steps(&mut b, 2);
    assert!(!b.position_valid());
}
