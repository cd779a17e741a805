//! `serve` over loopback UDP: a raw-mavlink client (this file) against the
//! SITL autopilot run in-process on its own thread. The client binds
//! 127.0.0.1:0 and the SITL sends to it (`udpout:`); every wait has a
//! deadline, nothing sleeps. All of it runs on real time: the SITL's runtime is on
//! another thread, across real sockets, where a paused tokio clock would jump (and time
//! out the lockstep) whenever the SITL waits for a datagram still in flight.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::text_of;

use driftguard_sitl::autopilot::messages::{self, MavMessage};
use driftguard_sitl::autopilot::{
    AutopilotKind, Clock, LinkSpec, Mode, ServeConfig, ServeSummary, TickMessage, serve,
};
use driftguard_sitl::gnss::AttackKind;
use driftguard_sitl::scenario::Scenario;
use driftguard_sitl::world::{Command, Outcome, Source, World};
use mavlink::dialects::all as dialect;
use mavlink::{MavHeader, MavlinkVersion, Message, SigningConfig, SigningData};
use nalgebra::Vector3;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(10);

struct Sitl {
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<ServeSummary>>,
}

impl Sitl {
    /// Stop it and return its summary.
    fn stop(mut self) -> ServeSummary {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        self.thread.take().unwrap().join().unwrap()
    }

    /// Wait for it to end by itself (exit on outcome).
    fn join(mut self) -> ServeSummary {
        self.thread.take().unwrap().join().unwrap()
    }
}

impl Drop for Sitl {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
    }
}

struct Client {
    sock: UdpSocket,
    peer: Option<SocketAddr>,
    seq: u8,
    signing: Option<SigningData>,
    buf: Vec<u8>,
}

fn world(attack: Option<AttackKind>, seed: u64) -> World {
    World::new(&Scenario::paper().unwrap(), attack, seed).unwrap()
}

fn start(world: World, clock: Clock, exit: bool, key: Option<[u8; 32]>) -> (Sitl, Client) {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = sock.local_addr().unwrap().port();
    let cfg = ServeConfig {
        world,
        link: LinkSpec::Address(format!("udpout:127.0.0.1:{port}")),
        clock,
        exit_on_outcome: exit,
        signing_key: key,
        system_id: 1,
        params: Vec::new(),
        autopilot: AutopilotKind::ArduPilot,
    };
    let client = Client {
        sock,
        peer: None,
        seq: 0,
        signing: None,
        buf: vec![0u8; 4096],
    };
    (spawn(cfg), client)
}

/// `serve(cfg)` on its own thread and current-thread runtime, until stopped.
fn spawn(cfg: ServeConfig) -> Sitl {
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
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
    Sitl {
        stop: Some(tx),
        thread: Some(thread),
    }
}

/// COMMAND_LONG parameters: `first`, then zeros.
fn params(first: &[f32]) -> [f32; 7] {
    let mut p = [0.0; 7];
    p[..first.len()].copy_from_slice(first);
    p
}

fn lockstep() -> Clock {
    Clock::Lockstep {
        timeout: Duration::from_secs(30),
        tick: TickMessage::setpoint(),
    }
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
    fn wait_for<T>(
        &mut self,
        what: &str,
        mut f: impl FnMut(&MavHeader, &MavMessage) -> Option<T>,
    ) -> T {
        let deadline = Instant::now() + WAIT;
        while let Some((h, m)) = self.recv(deadline) {
            if let Some(t) = f(&h, &m) {
                return t;
            }
        }
        panic!("no {what} within {WAIT:?}");
    }

    fn heartbeat(&mut self) -> dialect::HEARTBEAT_DATA {
        self.wait_for("HEARTBEAT", |h, m| match m {
            MavMessage::HEARTBEAT(hb) => {
                assert_eq!((h.system_id, h.component_id), (1, 1));
                Some(hb.clone())
            }
            _ => None,
        })
    }

    fn send_version(&mut self, msg: &MavMessage, version: MavlinkVersion) {
        let peer = match self.peer {
            Some(p) => p,
            None => {
                self.heartbeat();
                self.peer.unwrap()
            }
        };
        let header = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut out = Vec::new();
        mavlink::write_versioned_msg_signed(&mut out, version, header, msg, self.signing.as_ref())
            .unwrap();
        self.sock.send_to(&out, peer).unwrap();
    }

    fn send(&mut self, msg: &MavMessage) {
        self.send_version(msg, MavlinkVersion::V2);
    }

    fn send_raw(&mut self, bytes: &[u8]) {
        let peer = self.peer.unwrap();
        self.sock.send_to(bytes, peer).unwrap();
    }

    fn command_msg(cmd: dialect::MavCmd, p: [f32; 7]) -> MavMessage {
        MavMessage::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command: cmd,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        })
    }

    /// Send a COMMAND_LONG and wait for its ack.
    fn command(&mut self, cmd: dialect::MavCmd, p: [f32; 7]) -> dialect::MavResult {
        self.send(&Self::command_msg(cmd, p));
        self.ack(cmd)
    }

    fn ack(&mut self, cmd: dialect::MavCmd) -> dialect::MavResult {
        self.wait_for("COMMAND_ACK", |_, m| match m {
            MavMessage::COMMAND_ACK(a) if a.command == cmd => {
                assert_eq!((a.target_system, a.target_component), (255, 190));
                Some(a.result)
            }
            _ => None,
        })
    }

    fn stream(&mut self, id: u32, interval_us: f32) {
        let r = self.command(
            dialect::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            params(&[id as f32, interval_us]),
        );
        assert_eq!(r, dialect::MavResult::MAV_RESULT_ACCEPTED, "stream {id}");
    }

    fn set_mode(&mut self, mode: u32) -> dialect::MavResult {
        self.command(
            dialect::MavCmd::MAV_CMD_DO_SET_MODE,
            params(&[1.0, mode as f32]),
        )
    }

    /// A GUIDED velocity setpoint (NED m/s) stamped `time_boot_ms`.
    fn setpoint(&mut self, time_boot_ms: u32, v_ned: [f32; 3]) {
        self.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
            dialect::SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms,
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
                type_mask: dialect::PositionTargetTypemask::from_bits_retain(0b1101_1100_0111),
                target_system: 1,
                target_component: 1,
                coordinate_frame: dialect::MavFrame::MAV_FRAME_LOCAL_NED,
            },
        ));
    }

    fn gps(&mut self) -> dialect::GPS_RAW_INT_DATA {
        self.wait_for("GPS_RAW_INT", |_, m| match m {
            MavMessage::GPS_RAW_INT(g) => Some(g.clone()),
            _ => None,
        })
    }
}

// Real time: the SITL's 1 Hz heartbeats are wall-clock ones, on another thread's runtime.
#[test]
fn streams_on_request_and_mode_changes_show_in_the_next_heartbeat() {
    let (sitl, mut c) = start(
        world(None, 3),
        Clock::Realtime { speedup: 20.0 },
        false,
        None,
    );
    let hb = c.heartbeat();
    assert_eq!(hb.mavtype, dialect::MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(
        hb.autopilot,
        dialect::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA
    );
    assert_eq!(hb.custom_mode, 4, "starts in GUIDED");
    assert!(
        hb.base_mode
            .contains(dialect::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert!(
        hb.base_mode
            .contains(dialect::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    );
    // Nothing but HEARTBEAT until asked (one more heartbeat period; the
    // world ticks 100 times a second meanwhile).
    let mut others = Vec::new();
    c.wait_for("second HEARTBEAT", |_, m| match m {
        MavMessage::HEARTBEAT(_) => Some(()),
        other => {
            others.push(other.message_name());
            None
        }
    });
    assert!(others.is_empty(), "unrequested: {others:?}");

    for id in [
        messages::ids::GPS_RAW_INT,
        messages::ids::ADSB_VEHICLE,
        messages::ids::SIM_STATE,
    ] {
        c.stream(id, 200_000.0);
    }
    let gps = c.gps();
    assert_eq!(gps.fix_type, dialect::GpsFixType::GPS_FIX_TYPE_3D_FIX);
    assert!(gps.h_acc > 0 && gps.v_acc > 0, "extension fields sent");
    assert!((gps.lat as f64 * 1e-7 - 52.07).abs() < 0.01);
    assert!(gps.satellites_visible >= 4);
    let chi2 = c.wait_for("GPS_CHI2", |_, m| match m {
        MavMessage::NAMED_VALUE_FLOAT(n) if n.name.to_str().unwrap() == "GPS_CHI2" => Some(n.value),
        _ => None,
    });
    assert!(chi2.is_finite() && chi2 >= 0.0);
    let adsb = c.wait_for("ADSB_VEHICLE", |_, m| match m {
        MavMessage::ADSB_VEHICLE(a) => Some(a.clone()),
        _ => None,
    });
    assert_eq!(adsb.ICAO_address, 0xABC123);
    assert!(
        adsb.flags
            .contains(dialect::AdsbFlags::ADSB_FLAGS_VALID_COORDS)
    );
    let sim = c.wait_for("SIM_STATE", |_, m| match m {
        MavMessage::SIM_STATE(s) => Some(s.clone()),
        _ => None,
    });
    assert!((sim.lat_int as f64 * 1e-7 - 52.07).abs() < 0.01);

    assert_eq!(c.set_mode(5), dialect::MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(c.heartbeat().custom_mode, 5, "LOITER in the next heartbeat");
    assert_eq!(c.set_mode(99), dialect::MavResult::MAV_RESULT_DENIED);
    assert_eq!(c.heartbeat().custom_mode, 5);
    // An unknown command.
    assert_eq!(
        c.command(dialect::MavCmd::MAV_CMD_DO_PARACHUTE, [0.0; 7]),
        dialect::MavResult::MAV_RESULT_UNSUPPORTED
    );
    // A command for another system gets no answer: the next ack is ours.
    let mut other = Client::command_msg(dialect::MavCmd::MAV_CMD_DO_SET_MODE, params(&[1.0, 6.0]));
    if let MavMessage::COMMAND_LONG(cl) = &mut other {
        cl.target_system = 7;
    }
    c.send(&other);
    assert_eq!(c.set_mode(17), dialect::MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(c.heartbeat().custom_mode, 17);
    let s = sitl.stop();
    assert_eq!(s.report.mode, Mode::Brake);
    assert_eq!(s.counters.unsupported, 1);
    assert!(s.report.steps > 0, "real-time clock ticked");
}

#[test]
fn lockstep_advances_exactly_one_tick_per_setpoint_and_replays_the_world() {
    let seed = 11;
    let (sitl, mut c) = start(world(None, seed), lockstep(), false, None);
    let mut replica = world(None, seed);
    c.stream(messages::ids::GPS_RAW_INT, 200_000.0);
    let mut gps = c.gps();
    assert_eq!(gps.time_usec, 1_000_000, "step 0 at boot + 1 s");
    let v_ned = [3.0f32, 2.5, -0.5];
    let v_enu = Vector3::new(
        f64::from(v_ned[1]),
        f64::from(v_ned[0]),
        -f64::from(v_ned[2]),
    );
    for k in 1..=20u64 {
        let stamp = u32::try_from(gps.time_usec / 1000).unwrap();
        c.setpoint(stamp, v_ned);
        if k % 5 == 0 {
            c.setpoint(stamp, v_ned); // a duplicate: stale, must not advance
        }
        gps = c.gps();
        assert_eq!(
            gps.time_usec,
            1_000_000 + k * 200_000,
            "one tick per setpoint"
        );
        replica.step(&Command::Velocity(v_enu));
        let obs = replica.observation();
        let MavMessage::GPS_RAW_INT(want) = messages::gps_raw_int(
            obs,
            replica.frame(),
            replica.scenario().gnss.code_sigma_m,
            gps.time_usec,
        ) else {
            panic!()
        };
        assert_eq!((gps.lat, gps.lon, gps.alt), (want.lat, want.lon, want.alt));
    }
    // An acked command after the last duplicate: everything before it has
    // been handled when the ack comes.
    let r = c.command(dialect::MavCmd::MAV_CMD_REQUEST_MESSAGE, [0.0; 7]);
    assert_eq!(r, dialect::MavResult::MAV_RESULT_ACCEPTED);
    let s = sitl.stop();
    assert_eq!(s.report.steps, 20);
    assert_eq!(s.tick_messages, 20);
    assert_eq!(s.stale_tick_messages, 4);
    assert_eq!(s.lockstep_timeouts, 0);
    assert_eq!(s.counters.setpoints, 24);
}

#[test]
fn ekf_source_set_2_is_acked_and_global_position_follows_the_inertial_estimate() {
    let seed = 5;
    let (sitl, mut c) = start(world(None, seed), lockstep(), false, None);
    let mut replica = world(None, seed);
    c.stream(messages::ids::GLOBAL_POSITION_INT, 200_000.0);
    c.stream(messages::ids::EKF_STATUS_REPORT, 200_000.0);
    c.stream(messages::ids::GPS_RAW_INT, 200_000.0);
    let mut gps = c.gps();
    let v_ned = [2.0f32, 2.0, 0.0];
    let v_enu = Vector3::new(2.0, 2.0, 0.0);
    let fly = |c: &mut Client, replica: &mut World, gps: &mut dialect::GPS_RAW_INT_DATA| {
        let stamp = u32::try_from(gps.time_usec / 1000).unwrap();
        c.setpoint(stamp, v_ned);
        replica.step(&Command::Velocity(v_enu));
        let (pos, ekf) = c.wait_for("GLOBAL_POSITION_INT + EKF", {
            let mut ekf = None;
            move |_, m| match m {
                MavMessage::EKF_STATUS_REPORT(e) => {
                    ekf = Some(e.flags);
                    None
                }
                MavMessage::GLOBAL_POSITION_INT(p) => Some((p.clone(), ekf.unwrap())),
                _ => None,
            }
        });
        *gps = c.gps();
        (pos, ekf)
    };
    for _ in 0..5 {
        let (_, ekf) = fly(&mut c, &mut replica, &mut gps);
        assert!(ekf.contains(dialect::EkfStatusFlags::EKF_POS_HORIZ_ABS));
    }
    let r = c.command(dialect::MavCmd::MAV_CMD_SET_EKF_SOURCE_SET, params(&[2.0]));
    assert_eq!(r, dialect::MavResult::MAV_RESULT_ACCEPTED);
    let text = c.wait_for("STATUSTEXT", |_, m| text_of(m));
    assert_eq!(text, "SITL: EKF source set 2 (inertial)");
    replica.set_source(Source::Inertial);
    for _ in 0..10 {
        let (pos, ekf) = fly(&mut c, &mut replica, &mut gps);
        assert!(!ekf.contains(dialect::EkfStatusFlags::EKF_POS_HORIZ_ABS));
        let obs = replica.observation();
        assert_eq!(obs.estimator.source, Source::Inertial);
        let MavMessage::GLOBAL_POSITION_INT(want) =
            messages::global_position_int(obs, replica.frame(), pos.time_boot_ms)
        else {
            panic!()
        };
        assert_eq!((pos.lat, pos.lon, pos.alt), (want.lat, want.lon, want.alt));
    }
    // Source set 3 is not configured.
    let r = c.command(dialect::MavCmd::MAV_CMD_SET_EKF_SOURCE_SET, params(&[3.0]));
    assert_eq!(r, dialect::MavResult::MAV_RESULT_DENIED);
    let s = sitl.stop();
    assert_eq!(s.report.source, Source::Inertial);
    assert_eq!(s.report.steps, 15);
}

#[test]
fn auto_flies_to_the_goal_and_the_sitl_exits_on_the_outcome() {
    let (sitl, mut c) = start(world(None, 2), lockstep(), true, None);
    c.stream(messages::ids::GPS_RAW_INT, 200_000.0);
    let mut gps = c.gps();
    assert_eq!(c.set_mode(3), dialect::MavResult::MAV_RESULT_ACCEPTED);
    let mut outcome = None;
    let t0 = Instant::now();
    for _ in 0..600 {
        // In AUTO the setpoint is ignored but still ticks the lockstep.
        c.setpoint(u32::try_from(gps.time_usec / 1000).unwrap(), [0.0; 3]);
        let next = c.wait_for("GPS_RAW_INT or outcome", |_, m| match m {
            MavMessage::GPS_RAW_INT(g) => Some(Ok(g.clone())),
            other => text_of(other).map(Err),
        });
        match next {
            Ok(g) => gps = g,
            Err(text) => {
                outcome = Some(text);
                break;
            }
        }
    }
    assert_eq!(outcome.as_deref(), Some("SITL: outcome goal"));
    let s = sitl.join();
    // Information only (not asserted): the lockstep round-trip speed.
    let wall_s = t0.elapsed().as_secs_f64();
    eprintln!(
        "lockstep: {} ticks in {:.1} ms = {:.0} ticks/s = {:.0}x real time",
        s.report.steps,
        wall_s * 1e3,
        f64::from(s.report.steps) / wall_s,
        s.report.t_s / wall_s
    );
    assert_eq!(s.report.outcome, Some(Outcome::Goal));
    assert!(s.report.goal_distance_m <= 5.0);
    assert!((250..400).contains(&s.report.steps), "{}", s.report.steps);
    let line = s.to_json_line();
    assert!(
        line.starts_with("{\"outcome\":\"goal\",\"steps\":"),
        "{line}"
    );
    assert!(line.contains("\"lockstep_timeouts\":0"), "{line}");
}

/// A CRC-valid MAVLink 2 HEARTBEAT whose MAV_TYPE is not in the enum.
fn invalid_enum_heartbeat() -> Vec<u8> {
    let hb = MavMessage::HEARTBEAT(dialect::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: dialect::MavType::MAV_TYPE_GCS,
        autopilot: dialect::MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: dialect::MavModeFlag::empty(),
        system_status: dialect::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let mut f = Vec::new();
    mavlink::write_versioned_msg(&mut f, MavlinkVersion::V2, header, &hb).unwrap();
    let len = usize::from(f[1]);
    f[10 + 4] = 250; // payload: custom_mode (4 bytes), then type
    let crc = mavlink::calculate_crc(&f[1..10 + len], MavMessage::extra_crc(0));
    f[10 + len..10 + len + 2].copy_from_slice(&crc.to_le_bytes());
    f
}

#[test]
fn mavlink1_junk_and_unknown_enums_are_survived_and_counted() {
    let (sitl, mut c) = start(world(None, 1), lockstep(), false, None);
    c.heartbeat();
    // Junk ending in what looks like the start of a long frame.
    c.send_raw(b"\x00\x01garbage, not mavlink \xfe\xfd");
    c.send_raw(&invalid_enum_heartbeat());
    // pymavlink's default: MAVLink 1.
    c.send_version(
        &Client::command_msg(dialect::MavCmd::MAV_CMD_DO_SET_MODE, params(&[1.0, 6.0])),
        MavlinkVersion::V1,
    );
    assert_eq!(
        c.ack(dialect::MavCmd::MAV_CMD_DO_SET_MODE),
        dialect::MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(c.heartbeat().custom_mode, 6, "RTL");
    let s = sitl.stop();
    assert_eq!(s.invalid_enum, 1);
    assert_eq!(s.parse_errors, 1);
    assert_eq!(s.report.mode, Mode::Rtl);
}

#[test]
fn with_a_signing_key_only_signed_commands_are_obeyed() {
    let key = [0x5a; 32];
    let (sitl, mut c) = start(world(None, 1), lockstep(), false, Some(key));
    c.heartbeat();
    // Unsigned: dropped (no HOME_POSITION, no ack).
    c.send(&Client::command_msg(
        dialect::MavCmd::MAV_CMD_REQUEST_MESSAGE,
        params(&[messages::ids::HOME_POSITION as f32]),
    ));
    c.signing = Some(SigningData::from_config(SigningConfig::new(
        key, 0, true, false,
    )));
    c.send(&Client::command_msg(
        dialect::MavCmd::MAV_CMD_DO_SET_MODE,
        params(&[1.0, 17.0]),
    ));
    let first = c.wait_for("a reply", |_, m| match m {
        MavMessage::COMMAND_ACK(a) => Some(a.command),
        MavMessage::HOME_POSITION(_) => Some(dialect::MavCmd::MAV_CMD_REQUEST_MESSAGE),
        _ => None,
    });
    assert_eq!(first, dialect::MavCmd::MAV_CMD_DO_SET_MODE);
    assert_eq!(c.heartbeat().custom_mode, 17);
    // A wrong key is as bad as none.
    c.signing = Some(SigningData::from_config(SigningConfig::new(
        [1; 32], 0, true, false,
    )));
    c.send(&Client::command_msg(
        dialect::MavCmd::MAV_CMD_DO_SET_MODE,
        params(&[1.0, 5.0]),
    ));
    c.signing = Some(SigningData::from_config(SigningConfig::new(
        key, 0, true, false,
    )));
    assert_eq!(
        c.command(dialect::MavCmd::MAV_CMD_DO_SET_MODE, params(&[1.0, 9.0])),
        dialect::MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(c.heartbeat().custom_mode, 9, "LAND, never LOITER");
    let s = sitl.stop();
    assert_eq!(s.counters.commands, 2);
}

// Real time: the 1.5 s lockstep timeout runs on the SITL's thread; a paused clock there
// would also fire it while the client's `q` is in flight.
#[test]
fn a_designated_named_value_ticks_the_lockstep_and_silence_times_out() {
    let clock = Clock::Lockstep {
        // Long enough that the client's `q` always comes first, even on a
        // loaded box; the silence below then costs one timeout.
        timeout: Duration::from_millis(1500),
        tick: TickMessage::parse("NAMED_VALUE_FLOAT:q").unwrap(),
    };
    let (sitl, mut c) = start(world(None, 6), clock, false, None);
    c.stream(messages::ids::GPS_RAW_INT, 200_000.0);
    let g0 = c.gps();
    let nvf = |name: &str, t: u32| {
        MavMessage::NAMED_VALUE_FLOAT(dialect::NAMED_VALUE_FLOAT_DATA {
            time_boot_ms: t,
            value: 0.5,
            name: name.into(),
        })
    };
    // A value of another name does not tick; `q` does, once per stamp.
    c.send(&nvf("rl", 0));
    let stamp = u32::try_from(g0.time_usec / 1000).unwrap();
    c.send(&nvf("q", stamp));
    let g1 = c.gps();
    assert_eq!(g1.time_usec, g0.time_usec + 200_000);
    // Silence: the timeout advances anyway (counted).
    let g2 = c.gps();
    assert_eq!(g2.time_usec, g1.time_usec + 200_000);
    let s = sitl.stop();
    assert_eq!(s.tick_messages, 1);
    assert!(s.lockstep_timeouts >= 1);
    assert!(TickMessage::parse("NOT_A_MESSAGE").is_err());
    assert!(TickMessage::parse("HEARTBEAT:q").is_err());
}

#[test]
fn serves_over_tcp_too() {
    use std::io::Write;
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(listener.accept().map(|(s, _)| s));
    });
    let mut cfg = ServeConfig::new(
        world(None, 1),
        LinkSpec::Address(format!("tcpout:127.0.0.1:{port}")),
    );
    cfg.clock = lockstep();
    let sitl = spawn(cfg);
    let stream = rx.recv_timeout(WAIT).unwrap().unwrap();
    stream.set_read_timeout(Some(WAIT)).unwrap();
    let mut writer = stream.try_clone().unwrap();
    let mut reader = mavlink::MavlinkReader::new(std::io::BufReader::new(stream));
    let (h, m) = reader.read_any_message::<MavMessage>().unwrap();
    assert_eq!((h.system_id, h.component_id), (1, 1));
    assert_eq!(m.message_name(), "HEARTBEAT");
    let mut out = Vec::new();
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let cmd = Client::command_msg(dialect::MavCmd::MAV_CMD_DO_SET_MODE, params(&[1.0, 5.0]));
    mavlink::write_versioned_msg(&mut out, MavlinkVersion::V2, header, &cmd).unwrap();
    writer.write_all(&out).unwrap();
    let deadline = Instant::now() + WAIT;
    let ack = loop {
        assert!(Instant::now() < deadline, "no ack over TCP");
        if let (_, MavMessage::COMMAND_ACK(a)) = reader.read_any_message::<MavMessage>().unwrap() {
            break a;
        }
    };
    assert_eq!(ack.result, dialect::MavResult::MAV_RESULT_ACCEPTED);
    let s = sitl.stop();
    assert_eq!(s.report.mode, Mode::Loiter);
}

#[test]
fn a_prebound_udpin_socket_answers_whoever_spoke() {
    let sitl_sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let sitl_addr = sitl_sock.local_addr().unwrap();
    let mut cfg = ServeConfig::new(
        world(None, 1),
        LinkSpec::Udp {
            socket: sitl_sock,
            inbound: true,
        },
    );
    cfg.clock = lockstep();
    let sitl = spawn(cfg);
    let mut c = Client {
        sock: UdpSocket::bind("127.0.0.1:0").unwrap(),
        peer: Some(sitl_addr),
        seq: 0,
        signing: None,
        buf: vec![0u8; 4096],
    };
    // The SITL knows nobody until we speak; then it answers us.
    assert_eq!(
        c.command(
            dialect::MavCmd::MAV_CMD_REQUEST_MESSAGE,
            params(&[messages::ids::HOME_POSITION as f32])
        ),
        dialect::MavResult::MAV_RESULT_ACCEPTED
    );
    let home = c.wait_for("HOME_POSITION", |_, m| match m {
        MavMessage::HOME_POSITION(h) => Some(h.clone()),
        _ => None,
    });
    assert_eq!(home.latitude, 520_700_000);
    assert_eq!(c.heartbeat().custom_mode, 4);
    let s = sitl.stop();
    assert_eq!(s.counters.commands, 1);
}

#[test]
fn sensor_samples_arrive_before_each_fix_over_udp_and_match_the_world() {
    let seed = 17;
    let (sitl, mut c) = start(world(None, seed), lockstep(), false, None);
    let mut replica = world(None, seed);
    c.stream(messages::ids::HIGHRES_IMU, 20_000.0);
    c.stream(messages::ids::ATTITUDE, 20_000.0);
    c.stream(messages::ids::GPS_RAW_INT, 200_000.0);
    let mut gps = c.gps();
    let v_ned = [2.0f32, -1.0, -0.5];
    let v_enu = Vector3::new(
        f64::from(v_ned[1]),
        f64::from(v_ned[0]),
        -f64::from(v_ned[2]),
    );
    for k in 1..=5u64 {
        c.setpoint(u32::try_from(gps.time_usec / 1000).unwrap(), v_ned);
        let mut imu = Vec::new();
        let mut att = Vec::new();
        gps = c.wait_for("GPS_RAW_INT", |_, m| match m {
            MavMessage::HIGHRES_IMU(d) => {
                imu.push(d.clone());
                None
            }
            MavMessage::ATTITUDE(d) => {
                att.push(d.clone());
                None
            }
            MavMessage::GPS_RAW_INT(g) => Some(g.clone()),
            _ => None,
        });
        assert_eq!(gps.time_usec, 1_000_000 + k * 200_000);
        let stamps: Vec<u64> = imu.iter().map(|d| d.time_usec).collect();
        let want: Vec<u64> = (1..=10)
            .map(|i| 1_000_000 + (k - 1) * 200_000 + i * 20_000)
            .collect();
        assert_eq!(stamps, want, "tick {k}: every sample, before the fix");
        assert_eq!(att.len(), 10);
        replica.step(&Command::Velocity(v_enu));
        for (got, s) in imu.iter().zip(replica.imu_samples()) {
            let f = s.specific_force_frd_m_s2;
            assert_eq!(
                [got.xacc, got.yacc, got.zacc],
                [f.x as f32, f.y as f32, f.z as f32]
            );
            assert_eq!(got.abs_pressure, (s.pressure_pa / 100.0) as f32);
        }
        for (got, s) in att.iter().zip(replica.imu_samples()) {
            assert_eq!(got.roll, s.attitude_published.roll_rad as f32);
            assert_eq!(got.yaw, s.attitude_published.yaw_rad as f32);
        }
    }
    let s = sitl.stop();
    assert_eq!(s.report.steps, 5);
    assert_eq!(s.lockstep_timeouts, 0);
}

/// ODOMETRY as a companion sends it to ArduPilot (the daemon's convention): pose NED
/// about the origin labelled MAV_FRAME_LOCAL_FRD, velocity NED through the identity
/// quaternion labelled MAV_FRAME_BODY_FRD.
fn odometry(pos_enu: Vector3<f64>, vel_enu: Vector3<f64>, time_usec: u64) -> MavMessage {
    let mut cov = [0f32; 21];
    cov[0] = 4.0;
    cov[6] = 4.0;
    cov[11] = 9.0;
    cov[15] = f32::NAN;
    cov[18] = f32::NAN;
    cov[20] = f32::NAN;
    MavMessage::ODOMETRY(dialect::ODOMETRY_DATA {
        time_usec,
        x: pos_enu.y as f32,
        y: pos_enu.x as f32,
        z: -pos_enu.z as f32,
        q: [1.0, 0.0, 0.0, 0.0],
        vx: vel_enu.y as f32,
        vy: vel_enu.x as f32,
        vz: -vel_enu.z as f32,
        rollspeed: f32::NAN,
        pitchspeed: f32::NAN,
        yawspeed: f32::NAN,
        pose_covariance: cov,
        velocity_covariance: cov,
        frame_id: dialect::MavFrame::MAV_FRAME_LOCAL_FRD,
        child_frame_id: dialect::MavFrame::MAV_FRAME_BODY_FRD,
        reset_counter: 1,
        estimator_type: dialect::MavEstimatorType::MAV_ESTIMATOR_TYPE_UNKNOWN,
        quality: 0,
    })
}

fn position_estimate(lat_e7: i32, lon_e7: i32) -> MavMessage {
    MavMessage::COMMAND_INT(dialect::COMMAND_INT_DATA {
        param1: 1.0,
        param2: 0.0,
        param3: 3.0,
        param4: f32::NAN,
        x: lat_e7,
        y: lon_e7,
        z: f32::NAN,
        command: dialect::MavCmd::MAV_CMD_EXTERNAL_POSITION_ESTIMATE,
        target_system: 1,
        target_component: 1,
        frame: dialect::MavFrame::MAV_FRAME_GLOBAL,
        current: 0,
        autocontinue: 0,
    })
}

/// What one lockstep tick brought: GLOBAL_POSITION_INT, EKF_STATUS_REPORT flags, the
/// STATUSTEXTs, and the tick's fix (GPS_RAW_INT comes last in a tick).
struct TickSeen {
    pos: dialect::GLOBAL_POSITION_INT_DATA,
    ekf: dialect::EkfStatusFlags,
    texts: Vec<String>,
    gps: dialect::GPS_RAW_INT_DATA,
}

impl Client {
    /// Step the lockstep SITL once (after `before`, e.g. an ODOMETRY) and collect the tick.
    fn tick(&mut self, gps: &dialect::GPS_RAW_INT_DATA, before: Option<MavMessage>) -> TickSeen {
        if let Some(m) = before {
            self.send(&m);
        }
        let stamp = u32::try_from(gps.time_usec / 1000).unwrap();
        self.setpoint(stamp, [0.0, 0.0, 0.0]);
        let mut pos = None;
        let mut ekf = None;
        let mut texts = Vec::new();
        let gps = self.wait_for("a tick", |_, m| match m {
            MavMessage::GLOBAL_POSITION_INT(p) => {
                pos = Some(p.clone());
                None
            }
            MavMessage::EKF_STATUS_REPORT(e) => {
                ekf = Some(e.flags);
                None
            }
            MavMessage::STATUSTEXT(_) => {
                texts.extend(text_of(m));
                None
            }
            MavMessage::GPS_RAW_INT(g) => Some(g.clone()),
            _ => None,
        });
        TickSeen {
            pos: pos.unwrap(),
            ekf: ekf.unwrap(),
            texts,
            gps,
        }
    }
}

// Real time (see above). Issue 14: the estimator's source set 2 navigates on the
// companion's ODOMETRY while it is fresh and dead-reckons otherwise, and says which.
#[test]
fn source_set_2_follows_the_companions_odometry_and_dead_reckons_when_it_stops() {
    use dialect::EkfStatusFlags as F;
    use dialect::MavResult as R;
    let seed = 9;
    let (sitl, mut c) = start(world(None, seed), lockstep(), false, None);
    let replica = world(None, seed);
    let frame = *replica.frame();
    let dt_s = replica.dt_s();
    c.stream(messages::ids::GLOBAL_POSITION_INT, 200_000.0);
    c.stream(messages::ids::EKF_STATUS_REPORT, 200_000.0);
    c.stream(messages::ids::GPS_RAW_INT, 200_000.0);
    let mut gps = c.gps();
    let t = c.tick(&gps, None);
    gps = t.gps;
    assert!(t.ekf.contains(F::EKF_POS_HORIZ_ABS));
    // On GNSS (source set 1) the EKF takes no position reset.
    let hold = frame.enu_to_geodetic(&Vector3::new(0.0, 0.0, 0.0));
    let (lat0, lon0) = (
        (hold.lat_rad.to_degrees() * 1e7).round() as i32,
        (hold.lon_rad.to_degrees() * 1e7).round() as i32,
    );
    c.send(&position_estimate(lat0, lon0));
    assert_eq!(
        c.ack(dialect::MavCmd::MAV_CMD_EXTERNAL_POSITION_ESTIMATE),
        R::MAV_RESULT_FAILED
    );
    // Only as COMMAND_INT.
    assert_eq!(
        c.command(
            dialect::MavCmd::MAV_CMD_EXTERNAL_POSITION_ESTIMATE,
            params(&[1.0, 0.0, 3.0])
        ),
        R::MAV_RESULT_COMMAND_INT_ONLY
    );
    let r = c.command(dialect::MavCmd::MAV_CMD_SET_EKF_SOURCE_SET, params(&[2.0]));
    assert_eq!(r, R::MAV_RESULT_ACCEPTED);
    let t = c.tick(&gps, None);
    gps = t.gps;
    assert!(
        t.texts.contains(&"EKF3 IMU0 stopped aiding".to_owned()),
        "{:?}",
        t.texts
    );

    // Stream a far position: the estimate follows it (carried over the tick by its velocity).
    let far = Vector3::new(800.0, -600.0, 40.0);
    let vel = Vector3::new(2.0, 1.0, 0.0);
    let mut said_extnav = 0;
    for k in 0..6 {
        let p = far + vel * (f64::from(k) * dt_s);
        let t = c.tick(&gps, Some(odometry(p, vel, gps.time_usec)));
        gps = t.gps;
        let want = frame.enu_to_geodetic(&(p + vel * dt_s));
        let lat = (want.lat_rad.to_degrees() * 1e7).round() as i32;
        let lon = (want.lon_rad.to_degrees() * 1e7).round() as i32;
        assert!(
            (t.pos.lat - lat).abs() <= 2 && (t.pos.lon - lon).abs() <= 2,
            "tick {k}: {:?} vs {lat} {lon}",
            t.pos
        );
        assert_eq!(t.pos.relative_alt, 40_000);
        assert!(t.ekf.contains(F::EKF_POS_HORIZ_ABS), "fusing ExternalNav");
        said_extnav += t
            .texts
            .iter()
            .filter(|s| *s == "EKF3 IMU0 is using external nav data")
            .count();
        if k == 2 {
            // While it fuses a fresh estimate it takes no one-shot reset either.
            c.send(&position_estimate(lat0, lon0));
            assert_eq!(
                c.ack(dialect::MavCmd::MAV_CMD_EXTERNAL_POSITION_ESTIMATE),
                R::MAV_RESULT_FAILED
            );
        }
    }
    assert_eq!(said_extnav, 1, "said once, at the change");

    // Stop: within EXTNAV_FRESH_S + a tick it dead-reckons and says so.
    let fresh_ticks = (driftguard_sitl::world::EXTNAV_FRESH_S / dt_s).floor() as usize;
    let mut stopped_at = None;
    for k in 0..=fresh_ticks + 1 {
        let t = c.tick(&gps, None);
        gps = t.gps;
        if t.texts.contains(&"EKF3 IMU0 stopped aiding".to_owned()) {
            assert!(!t.ekf.contains(F::EKF_POS_HORIZ_ABS), "dead-reckoning");
            stopped_at = Some(k);
            break;
        }
        assert!(t.ekf.contains(F::EKF_POS_HORIZ_ABS), "still fresh at {k}");
    }
    let stopped_at = stopped_at.expect("dead reckoning said within 0.5 s + a tick");
    // The last ODOMETRY came at world time T (before its tick's step); the k-th tick
    // without one steps to T + (k + 2)·dt: dead reckoning at the first such tick whose
    // estimate is older than EXTNAV_FRESH_S, i.e. within 0.5 s + a tick of it.
    let age_s = |k: usize| (k + 2) as f64 * dt_s;
    assert!(
        age_s(stopped_at) > driftguard_sitl::world::EXTNAV_FRESH_S
            && age_s(stopped_at) - dt_s <= driftguard_sitl::world::EXTNAV_FRESH_S,
        "stopped at {stopped_at}"
    );

    // Dead-reckoning, the one-shot reset is taken: the position jumps to it.
    let there = frame.enu_to_geodetic(&Vector3::new(-50.0, 70.0, 0.0));
    let (lat, lon) = (
        (there.lat_rad.to_degrees() * 1e7).round() as i32,
        (there.lon_rad.to_degrees() * 1e7).round() as i32,
    );
    c.send(&position_estimate(lat, lon));
    assert_eq!(
        c.ack(dialect::MavCmd::MAV_CMD_EXTERNAL_POSITION_ESTIMATE),
        R::MAV_RESULT_ACCEPTED
    );
    let t = c.tick(&gps, None);
    // The reset carries the estimate's own velocity over the tick: within a few metres.
    let got = frame.geodetic_to_enu(&driftguard_sitl::geo::Geodetic::from_deg(
        f64::from(t.pos.lat) * 1e-7,
        f64::from(t.pos.lon) * 1e-7,
        frame.home.alt_m,
    ));
    assert!(
        (got.x + 50.0).abs() < 5.0 && (got.y - 70.0).abs() < 5.0,
        "{got:?}"
    );
    let s = sitl.stop();
    assert_eq!(s.counters.extnav, 7, "6 ODOMETRY + 1 reset");
    assert_eq!(s.counters.extnav_rejected, 0);
}

#[test]
fn parameters_start_as_configured_and_param_set_is_kept_over_udp() {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = sock.local_addr().unwrap().port();
    let mut cfg = ServeConfig::new(
        world(None, 3),
        LinkSpec::Address(format!("udpout:127.0.0.1:{port}")),
    );
    cfg.clock = lockstep();
    cfg.params = vec![("EK3_SRC2_POSXY".to_owned(), 0.0)];
    let sitl = spawn(cfg);
    let mut c = Client {
        sock,
        peer: None,
        seq: 0,
        signing: None,
        buf: vec![0u8; 4096],
    };
    c.heartbeat(); // learn the SITL's address
    let name = |s: &str| {
        let mut b = [0u8; 16];
        b[..s.len()].copy_from_slice(s.as_bytes());
        b
    };
    let read = MavMessage::PARAM_REQUEST_READ(dialect::PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: name("EK3_SRC2_POSXY").into(),
    });
    let value = |c: &mut Client| {
        c.wait_for("PARAM_VALUE EK3_SRC2_POSXY", |_, m| match m {
            MavMessage::PARAM_VALUE(p) if p.param_id.to_str() == Ok("EK3_SRC2_POSXY") => {
                Some(p.param_value)
            }
            _ => None,
        })
    };
    c.send(&read);
    assert_eq!(value(&mut c), 0.0, "started with --param's value");
    c.send(&MavMessage::PARAM_SET(dialect::PARAM_SET_DATA {
        param_value: 6.0,
        target_system: 1,
        target_component: 1,
        param_id: name("EK3_SRC2_POSXY").into(),
        param_type: dialect::MavParamType::MAV_PARAM_TYPE_INT8,
    }));
    assert_eq!(value(&mut c), 6.0, "PARAM_SET echoed");
    c.send(&read);
    assert_eq!(value(&mut c), 6.0, "and kept");
    sitl.stop();
}

#[test]
fn an_unknown_parameter_to_start_with_is_refused() {
    let mut cfg = ServeConfig::new(
        world(None, 3),
        LinkSpec::Address("udpout:127.0.0.1:9".into()),
    );
    cfg.params = vec![("NO_SUCH_PARAM".to_owned(), 1.0)];
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let r = rt.block_on(serve(cfg, std::future::pending::<()>()));
    assert!(
        matches!(r, Err(driftguard_sitl::autopilot::ServeError::UnknownParam(n)) if n == "NO_SUCH_PARAM")
    );
}
