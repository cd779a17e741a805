//! `serve` as PX4 (`ServeConfig::autopilot = Px4`) over loopback UDP: a raw-mavlink
//! client (this file) against the SITL run in-process on its own thread, as in
//! `serve_loopback.rs`. The client binds 127.0.0.1:0 and the SITL sends to it
//! (`udpout:`); every wait has a deadline, nothing sleeps. It checks what a PX4
//! ground station sees without asking for anything: PX4's HEARTBEAT, the default
//! streams, the parameter protocol in PX4's encoding, a mode change in PX4's
//! encoding acknowledged and seen in the HEARTBEAT, and GNSS fusion turned off by
//! PARAM_SET EKF2_GPS_CTRL.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use driftguard_sitl::autopilot::messages::MavMessage;
use driftguard_sitl::autopilot::{AutopilotKind, Clock, LinkSpec, ServeConfig, serve};
use driftguard_sitl::scenario::Scenario;
use driftguard_sitl::world::World;
use mavlink::dialects::all as dialect;
use mavlink::{MavHeader, MavlinkVersion, Message};
use std::collections::BTreeSet;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(10);

struct Client {
    sock: UdpSocket,
    peer: Option<SocketAddr>,
    seq: u8,
    buf: Vec<u8>,
}

impl Client {
    /// The next frame, waiting at most until `deadline`.
    fn recv(&mut self, deadline: Instant) -> Option<(MavHeader, MavMessage)> {
        loop {
            let left = deadline.checked_duration_since(Instant::now())?;
            self.sock
                .set_read_timeout(Some(left.max(Duration::from_millis(1))))
                .unwrap();
            let Ok((n, from)) = self.sock.recv_from(&mut self.buf) else {
                return None;
            };
            self.peer = Some(from);
            let mut r = mavlink::MavlinkReader::new(&self.buf[..n]);
            if let Ok(frame) = r.read_any_message::<MavMessage>() {
                return Some(frame);
            }
        }
    }

    /// Receive until `f` accepts a frame (deadline [`WAIT`]).
    fn wait_for<T>(&mut self, what: &str, mut f: impl FnMut(&MavMessage) -> Option<T>) -> T {
        let deadline = Instant::now() + WAIT;
        while let Some((h, m)) = self.recv(deadline) {
            assert_eq!((h.system_id, h.component_id), (1, 1));
            if let Some(t) = f(&m) {
                return t;
            }
        }
        panic!("no {what} within {WAIT:?}");
    }

    fn send(&mut self, msg: &MavMessage) {
        let peer = self.peer.expect("heard the SITL first");
        let header = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut out = Vec::new();
        mavlink::write_versioned_msg(&mut out, MavlinkVersion::V2, header, msg).unwrap();
        self.sock.send_to(&out, peer).unwrap();
    }
}

fn param_id(name: &str) -> [u8; 16] {
    let mut id = [0u8; 16];
    id[..name.len()].copy_from_slice(name.as_bytes());
    id
}

/// The PARAM_VALUE of `name`: (the integer its bits carry, its type).
fn param_bits(m: &MavMessage, name: &str) -> Option<(i32, dialect::MavParamType)> {
    match m {
        MavMessage::PARAM_VALUE(p) if p.param_id.to_str().ok() == Some(name) => {
            Some((p.param_value.to_bits() as i32, p.param_type))
        }
        _ => None,
    }
}

#[test]
fn px4_streams_unasked_answers_params_bytewise_and_changes_mode() {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = sock.local_addr().unwrap().port();
    let world = World::new(&Scenario::paper().unwrap(), None, 11).unwrap();
    let mut cfg = ServeConfig::new(world, LinkSpec::Address(format!("udpout:127.0.0.1:{port}")));
    cfg.clock = Clock::Realtime { speedup: 4.0 };
    cfg.autopilot = AutopilotKind::Px4;
    let (stop, rx) = tokio::sync::oneshot::channel::<()>();
    let thread = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(serve(cfg, async {
            let _ = rx.await;
        }))
        .unwrap()
    });
    let mut c = Client {
        sock,
        peer: None,
        seq: 0,
        buf: vec![0u8; 4096],
    };

    let hb = c.wait_for("HEARTBEAT", |m| match m {
        MavMessage::HEARTBEAT(hb) => Some(hb.clone()),
        _ => None,
    });
    assert_eq!(hb.autopilot, dialect::MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(hb.custom_mode, 6 << 16, "OFFBOARD");

    // PX4's default streams, without a single request.
    let want: BTreeSet<&str> = [
        "GPS_RAW_INT",
        "GLOBAL_POSITION_INT",
        "LOCAL_POSITION_NED",
        "ATTITUDE",
        "ATTITUDE_QUATERNION",
        "ALTITUDE",
        "ESTIMATOR_STATUS",
        "EXTENDED_SYS_STATE",
        "SYS_STATUS",
        "HOME_POSITION",
        "BATTERY_STATUS",
    ]
    .into();
    let mut seen = BTreeSet::new();
    c.wait_for("every default stream", |m| {
        seen.insert(m.message_name());
        want.is_subset(&seen).then_some(())
    });

    // The parameter protocol, bytewise: read, set, read back.
    let read = |name: &str| {
        MavMessage::PARAM_REQUEST_READ(dialect::PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 1,
            target_component: 1,
            param_id: param_id(name).into(),
        })
    };
    c.send(&read("EKF2_GPS_CTRL"));
    let v = c.wait_for("PARAM_VALUE", |m| param_bits(m, "EKF2_GPS_CTRL"));
    assert_eq!(v, (7, dialect::MavParamType::MAV_PARAM_TYPE_INT32));
    c.send(&MavMessage::PARAM_SET(dialect::PARAM_SET_DATA {
        param_value: f32::from_bits(0),
        target_system: 1,
        target_component: 1,
        param_id: param_id("EKF2_GPS_CTRL").into(),
        param_type: dialect::MavParamType::MAV_PARAM_TYPE_INT32,
    }));
    let v = c.wait_for("PARAM_VALUE echo", |m| param_bits(m, "EKF2_GPS_CTRL"));
    assert_eq!(v.0, 0);
    // GNSS no longer fused: EKF2 dead-reckons (nothing else aids it).
    c.wait_for("the dead-reckoning STATUSTEXT", |m| match m {
        MavMessage::STATUSTEXT(t) => {
            (t.text.to_str().ok() == Some("SITL: EKF2 dead reckoning")).then_some(())
        }
        _ => None,
    });

    // DO_SET_MODE AUTO.LOITER (main 4, sub 3): acknowledged, then in the HEARTBEAT.
    c.send(&MavMessage::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
        param1: 1.0,
        param2: 4.0,
        param3: 3.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command: dialect::MavCmd::MAV_CMD_DO_SET_MODE,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    }));
    let result = c.wait_for("COMMAND_ACK", |m| match m {
        MavMessage::COMMAND_ACK(a) if a.command == dialect::MavCmd::MAV_CMD_DO_SET_MODE => {
            Some(a.result)
        }
        _ => None,
    });
    assert_eq!(result, dialect::MavResult::MAV_RESULT_ACCEPTED);
    c.wait_for("HEARTBEAT in AUTO.LOITER", |m| match m {
        MavMessage::HEARTBEAT(hb) => (hb.custom_mode == 4 << 16 | 3 << 24).then_some(()),
        _ => None,
    });

    let _ = stop.send(());
    let summary = thread.join().unwrap();
    assert!(summary.to_json_line().contains("\"mode\":\"AUTO.LOITER\""));
    assert_eq!(summary.report.autopilot, AutopilotKind::Px4);
}
