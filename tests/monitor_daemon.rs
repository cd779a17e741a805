//! The daemon's shell and core against a scripted autopilot over loopback UDP
//! (`127.0.0.1:0`), with a scripted brain standing in for the tick: identity, stream
//! requests, the command protocol (ack, resend with confirmation+1, escalation), link
//! loss and recovery, junk / unknown-enum / other-system / out-of-range / MAVLink 1
//! frames, signing, and the record → replay byte-identity of the decision log.
//! Every wait has a deadline; nothing sleeps: the peer acts on what it receives.
//! These run on tokio's real clock: the shell's clock is tokio's, and a paused one
//! auto-advances (past ack and heartbeat timeouts) whenever the runtime waits for a
//! datagram that is still in flight. The same timeouts are checked on explicit times
//! against the sans-IO core at the end of this file.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{Shared, autopilot_ack as ack, link_options, text_of, udpin, udpout, within};

use std::future::Future;
use std::net::UdpSocket;
use std::sync::Arc;
use std::time::Duration;

use driftguard::config::{LogLevel, Mode, MonitorConfig};
use driftguard::daemon::{
    self, Brain, BrainOutput, Core, CoreConfig, Recorder, RunSummary, StopReason,
};
use driftguard::link::command::{CommandConfig, Completion};
use driftguard::link::encode;
use driftguard::link::frame::Outbox;
use driftguard::link::peer::SyntheticAutopilot;
use driftguard::link::tlog::{TlogReader, TlogWriter};
use driftguard::link::transport::{Link, SigningKey};
use driftguard::link::vocab::Outcome;
use driftguard::link::vocab::{Command, CopterMode, Identity, Severity, SpoofingState};
use driftguard::link::vocab::{TargetSystem, Telemetry};
use driftguard::link::{MavHeader, MavMessage, dialect};
use driftguard::monitor::decision_log::DecisionLog;
use driftguard::monitor::watchdog::LinkState;

const DEADLINE: Duration = Duration::from_secs(30);
/// The bound on each of the monitor's receives.
const MONITOR_RECV: Duration = Duration::from_millis(200);
/// The bound on each of the scripted autopilot's receives.
const PEER_RECV: Duration = Duration::from_secs(5);

/// Alarms at the `alarm_at`-th fix and runs the response chain; one JSON line per tick.
#[derive(Debug, Clone)]
struct Scripted {
    alarm_at: u64,
    chain: Vec<Command>,
    step: usize,
    ticks: u64,
    alarmed: bool,
    link: Vec<LinkState>,
    outcomes: Vec<Outcome>,
}

impl Scripted {
    fn new(alarm_at: u64, chain: Vec<Command>) -> Self {
        Self {
            alarm_at,
            chain,
            step: 0,
            ticks: 0,
            alarmed: false,
            link: Vec::new(),
            outcomes: Vec::new(),
        }
    }
}

impl Brain for Scripted {
    fn describe(&self) -> String {
        "scripted".to_owned()
    }
    fn on_telemetry(
        &mut self,
        now_us: driftguard::time::MonitorUs,
        t: &Telemetry,
        out: &mut BrainOutput,
    ) {
        let Telemetry::GpsRaw(fix) = t else { return };
        self.ticks += 1;
        let first = self.ticks == self.alarm_at;
        self.alarmed |= first;
        out.decision_line = Some(format!(
            "{{\"t_us\":{now_us},\"tick\":{},\"lat\":{},\"alarm\":{}}}",
            self.ticks, fix.lat_deg, self.alarmed
        ));
        out.is_event = first;
        out.setpoint_ned_m_s = Some([1.0, 0.0, 0.0]);
        out.values.push(("q", -1.5));
        if first {
            out.texts
                .push((Severity::Critical, "driftguard: GNSS spoofing alarm".into()));
            if let Some(c) = self.chain.first() {
                out.commands.push(*c);
            }
        }
    }
    fn on_command_outcome(
        &mut self,
        _now_us: driftguard::time::MonitorUs,
        c: &Completion,
        out: &mut BrainOutput,
    ) {
        self.outcomes.push(c.outcome);
        if c.outcome.needs_escalation() {
            self.step += 1;
            if let Some(next) = self.chain.get(self.step) {
                out.commands.push(*next);
            }
        }
    }
    fn on_link_state(&mut self, _now_us: driftguard::time::MonitorUs, state: LinkState) {
        self.link.push(state);
    }
    fn spoofing_state(&self) -> SpoofingState {
        if self.alarmed {
            SpoofingState::Detected
        } else {
            SpoofingState::NotSpoofed
        }
    }
    fn ticks(&self) -> u64 {
        self.ticks
    }
}

fn core_config(ack_timeout_us: u64, heartbeat_timeout_us: u64) -> CoreConfig {
    let defaults = MonitorConfig::default();
    CoreConfig {
        mode: Mode::Fly,
        target: TargetSystem::FirstAutopilot,
        heartbeat_timeout_us,
        streams: defaults.streams,
        commands: CommandConfig {
            ack_timeout_us,
            max_attempts: 3,
            in_progress_timeout_us: 10_000_000,
        },
        response_text: "ekf-source,mode:rtl".to_owned(),
        passive: false,
        readiness: None,
    }
}

/// The monitor's udpin link on an ephemeral port, and the autopilot's udpout link to it.
async fn links(
    key_monitor: Option<&SigningKey>,
    key_peer: Option<&SigningKey>,
) -> (Link, Link, std::net::SocketAddr) {
    // The monitor's identity is set per send from the vehicle's id; this one is unused.
    let (monitor, addr) = udpin(link_options(
        Identity::companion(0),
        key_monitor,
        MONITOR_RECV,
    ))
    .await;
    let peer = udpout(
        addr,
        link_options(Identity::autopilot(1), key_peer, PEER_RECV),
    )
    .await;
    (monitor, peer, addr)
}

/// The vehicle: system 1's autopilot (component 1).
const VEHICLE: SyntheticAutopilot = SyntheticAutopilot { system_id: 1 };

fn autopilot_heartbeat() -> MavMessage {
    VEHICLE.heartbeat(4).1
}

/// The `i`-th fix (every 200 ms from 1 s) at `lat_deg`, 8.5°E.
fn gps(i: u64, lat_deg: f64) -> MavMessage {
    VEHICLE
        .gps_fix_3d(
            1_000_000 + i * 200_000,
            (lat_deg * 1e7) as i32,
            (8.5 * 1e7) as i32,
            500_000,
        )
        .1
}

/// What the scripted autopilot saw.
#[derive(Debug, Default)]
struct Seen {
    frames: Vec<(MavHeader, MavMessage)>,
    /// Frames already matched by an [`until`] (each frame satisfies one wait).
    used: Vec<bool>,
}

impl Seen {
    fn texts(&self) -> Vec<String> {
        self.frames.iter().filter_map(|(_, m)| text_of(m)).collect()
    }
    fn commands(&self) -> Vec<(dialect::MavCmd, u8, f32)> {
        self.frames
            .iter()
            .filter_map(|(_, m)| match m {
                MavMessage::COMMAND_LONG(c) => Some((c.command, c.confirmation, c.param1)),
                _ => None,
            })
            .collect()
    }
}

/// Run the monitor's shell over `monitor` while `peer_script` runs; stop the shell
/// when the script ends.
async fn session<B: Brain, F: Future<Output = Seen>>(
    monitor: Link,
    core: &mut Core<B>,
    recorder: Option<Recorder>,
    peer_script: F,
) -> (RunSummary, Seen) {
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let shell = daemon::run(Arc::new(monitor), core, recorder, async {
        let _ = stop_rx.await;
    });
    let script = async {
        let seen = peer_script.await;
        let _ = stop_tx.send(());
        seen
    };
    let (summary, seen) = within(DEADLINE, async { tokio::join!(shell, script) }).await;
    (summary.unwrap(), seen)
}

fn scripted_core(
    brain: Scripted,
    cfg: CoreConfig,
    log: &Shared,
    level: LogLevel,
) -> Core<Scripted> {
    Core::new(cfg, brain, DecisionLog::new(Box::new(log.clone()), level)).unwrap()
}

/// A core whose brain never alarms here, with 1 s ack and 3 s heartbeat timeouts,
/// logging every tick.
fn quiet_core(log: &Shared) -> Core<Scripted> {
    scripted_core(
        Scripted::new(1_000, vec![]),
        core_config(1_000_000, 3_000_000),
        log,
        LogLevel::Tick,
    )
}

/// A core whose brain alarms at the first fix and answers it with the EKF source
/// switch, escalating to RTL; 50 ms ack timeout, 60 s heartbeat timeout.
fn escalating_core(log: &Shared) -> Core<Scripted> {
    scripted_core(
        Scripted::new(
            1,
            vec![
                Command::SetEkfSourceSet { set: 2 },
                Command::SetMode(CopterMode::Rtl),
            ],
        ),
        core_config(50_000, 60_000_000),
        log,
        LogLevel::Event,
    )
}

/// Stream requests are accepted; the EKF source command is ignored; RTL is accepted.
fn ignore_ekf_source(c: &dialect::COMMAND_LONG_DATA) -> Option<dialect::MavResult> {
    match c.command {
        dialect::MavCmd::MAV_CMD_SET_EKF_SOURCE_SET => None,
        _ => Some(dialect::MavResult::MAV_RESULT_ACCEPTED),
    }
}

/// Receive until `pred` holds for a frame (acking every COMMAND_LONG per `answer`).
async fn until(
    peer: &Link,
    seen: &mut Seen,
    answer: &mut impl FnMut(&dialect::COMMAND_LONG_DATA) -> Option<dialect::MavResult>,
    mut pred: impl FnMut(&MavMessage) -> bool,
) {
    // Frames received while waiting for something else count too.
    if let Some(j) = (0..seen.frames.len()).find(|&j| !seen.used[j] && pred(&seen.frames[j].1)) {
        seen.used[j] = true;
        return;
    }
    loop {
        let rx = peer
            .recv()
            .await
            .expect("monitor frame within the receive timeout");
        if matches!(rx.message, MavMessage::HEARTBEAT(_)) {
            // A live autopilot: a heartbeat for each of the companion's (1 Hz).
            peer.send(&autopilot_heartbeat()).await.unwrap();
        }
        if let MavMessage::COMMAND_LONG(c) = &rx.message
            && let Some(result) = answer(c)
        {
            peer.send(&ack(c.command, result)).await.unwrap();
        }
        if std::env::var_os("DEBUG_PEER").is_some() {
            eprintln!("peer got {:?}", rx.message);
        }
        let hit = pred(&rx.message);
        seen.frames.push((rx.header, rx.message));
        seen.used.push(hit);
        if hit {
            return;
        }
    }
}

/// Is `m` a STATUSTEXT containing `needle`?
fn says(m: &MavMessage, needle: &str) -> bool {
    text_of(m).is_some_and(|t| t.contains(needle))
}

fn is_stream_request(m: &MavMessage) -> bool {
    matches!(m, MavMessage::COMMAND_LONG(c) if c.command == dialect::MavCmd::MAV_CMD_REQUEST_MESSAGE)
}

/// The autopilot's first heartbeat, then receive until the monitor's first stream
/// request (it comes once the monitor has connected).
async fn greet(
    peer: &Link,
    seen: &mut Seen,
    answer: &mut impl FnMut(&dialect::COMMAND_LONG_DATA) -> Option<dialect::MavResult>,
) {
    peer.send(&autopilot_heartbeat()).await.unwrap();
    until(peer, seen, answer, is_stream_request).await;
}

fn accept_all(_: &dialect::COMMAND_LONG_DATA) -> Option<dialect::MavResult> {
    Some(dialect::MavResult::MAV_RESULT_ACCEPTED)
}

/// Heartbeat, then `n` fixes, each sent after the previous tick's NAMED_VALUE_FLOAT.
async fn fly_fixes(
    peer: &Link,
    seen: &mut Seen,
    answer: &mut impl FnMut(&dialect::COMMAND_LONG_DATA) -> Option<dialect::MavResult>,
    from: u64,
    n: u64,
) {
    for i in from..from + n {
        peer.send(&gps(i, 47.0 + i as f64 * 1e-6)).await.unwrap();
        until(peer, seen, answer, |m| {
            matches!(m, MavMessage::NAMED_VALUE_FLOAT(_))
        })
        .await;
    }
}

// Real time: real UDP sockets; a paused clock would jump past the 1 s ack timeout while a datagram is in flight.
#[tokio::test]
async fn identity_streams_alarm_and_acknowledged_response() {
    let (monitor, peer, _) = links(None, None).await;
    let log = Shared::default();
    let mut core = scripted_core(
        Scripted::new(3, vec![Command::SetEkfSourceSet { set: 2 }]),
        core_config(1_000_000, 3_000_000),
        &log,
        LogLevel::Event,
    );
    let script = async {
        let mut seen = Seen::default();
        // The stream requests come one per MAV_CMD in flight, each after the last ack.
        greet(&peer, &mut seen, &mut accept_all).await;
        fly_fixes(&peer, &mut seen, &mut accept_all, 0, 5).await;
        until(&peer, &mut seen, &mut accept_all, |m| {
            says(m, "SET_EKF_SOURCE_SET(2) accepted")
        })
        .await;
        // GNSS_INTEGRITY at 1 Hz reports the detection.
        until(&peer, &mut seen, &mut accept_all, |m| {
            matches!(m, MavMessage::GNSS_INTEGRITY(g) if g.spoofing_state == dialect::GpsSpoofingState::GPS_SPOOFING_STATE_DETECTED)
        })
        .await;
        seen
    };
    let (summary, seen) = session(monitor, &mut core, None, script).await;
    assert_eq!(summary.stop, StopReason::Shutdown);

    // Identity: the vehicle's system id, component 191, an onboard controller.
    let (h, _) = seen
        .frames
        .iter()
        .find(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_)))
        .expect("a companion heartbeat");
    assert_eq!((h.system_id, h.component_id), (1, 191));
    for (h, m) in &seen.frames {
        assert_eq!((h.system_id, h.component_id), (1, 191), "{m:?}");
        if let MavMessage::HEARTBEAT(hb) = m {
            assert_eq!(hb.mavtype, dialect::MavType::MAV_TYPE_ONBOARD_CONTROLLER);
            assert_eq!(hb.autopilot, dialect::MavAutopilot::MAV_AUTOPILOT_INVALID);
            assert_eq!(hb.base_mode.bits(), 0, "never claims ARMED");
        }
    }
    let cmds = seen.commands();
    let intervals: Vec<(f32, f32)> = seen
        .frames
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::COMMAND_LONG(c)
                if c.command == dialect::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL =>
            {
                Some((c.param1, c.param2))
            }
            _ => None,
        })
        .collect();
    assert!(
        intervals.contains(&(24.0, 200_000.0)),
        "GPS_RAW_INT at 5 Hz: {intervals:?}"
    );
    assert!(
        intervals.contains(&(246.0, 200_000.0)),
        "ADSB_VEHICLE: {intervals:?}"
    );
    assert!(cmds.contains(&(dialect::MavCmd::MAV_CMD_REQUEST_MESSAGE, 0, 242.0)));
    let ekf: Vec<_> = cmds
        .iter()
        .filter(|c| c.0 == dialect::MavCmd::MAV_CMD_SET_EKF_SOURCE_SET)
        .collect();
    assert_eq!(
        ekf,
        [&(dialect::MavCmd::MAV_CMD_SET_EKF_SOURCE_SET, 0, 2.0)],
        "sent once"
    );
    let texts = seen.texts();
    assert!(
        texts.iter().any(|t| t == "driftguard: GNSS spoofing alarm"),
        "{texts:?}"
    );
    // A setpoint every tick (fly mode), addressed to the autopilot.
    let setpoints = seen
        .frames
        .iter()
        .filter(|(_, m)| matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) if s.target_system == 1 && s.target_component == 1))
        .count();
    assert_eq!(setpoints, 5);

    assert_eq!(core.brain().ticks, 5);
    assert_eq!(core.brain().outcomes, [Outcome::Accepted]);
    let text = log.text();
    let lines: Vec<&str> = text.lines().collect();
    assert!(
        lines[0].starts_with("{\"event\":\"started\",\"mode\":\"fly\""),
        "{}",
        lines[0]
    );
    assert!(
        lines[1].starts_with("{\"event\":\"connected\""),
        "{}",
        lines[1]
    );
    // At the event level only the alarm tick is logged among the decisions.
    let decisions: Vec<&&str> = lines
        .iter()
        .filter(|l| l.starts_with("{\"t_us\""))
        .collect();
    assert_eq!(decisions.len(), 1, "{text}");
    assert!(decisions[0].contains("\"tick\":3"));
    assert!(
        text.contains("\"event\":\"command_outcome\"") && text.contains("\"outcome\":\"accepted\"")
    );
    assert!(
        lines.last().unwrap().starts_with("{\"event\":\"shutdown\""),
        "{text}"
    );
}

// Real time: real UDP sockets (the same 50 ms ack timeouts on explicit times: the sans-IO tests below).
#[tokio::test]
async fn silence_is_resent_with_confirmation_then_escalated() {
    let (monitor, peer, _) = links(None, None).await;
    let log = Shared::default();
    let mut core = escalating_core(&log);
    let mut answer = ignore_ekf_source;
    let script = async {
        let mut seen = Seen::default();
        greet(&peer, &mut seen, &mut answer).await;
        peer.send(&gps(0, 47.0)).await.unwrap();
        // Keep the link busy (each frame advances the monitor's clock-driven protocol)
        // until the escalation arrives.
        loop {
            let rx = peer.recv().await.unwrap();
            if let MavMessage::COMMAND_LONG(c) = &rx.message
                && let Some(r) = answer(c)
            {
                peer.send(&ack(c.command, r)).await.unwrap();
            }
            let done = says(&rx.message, "DO_SET_MODE(RTL) accepted");
            seen.frames.push((rx.header, rx.message));
            seen.used.push(done);
            if done {
                break;
            }
            peer.send(&autopilot_heartbeat()).await.unwrap();
        }
        seen
    };
    let (_, seen) = session(monitor, &mut core, None, script).await;
    let ekf: Vec<u8> = seen
        .commands()
        .iter()
        .filter(|c| c.0 == dialect::MavCmd::MAV_CMD_SET_EKF_SOURCE_SET)
        .map(|c| c.1)
        .collect();
    assert_eq!(
        ekf,
        [0, 1, 2],
        "resent with confirmation incremented, bounded"
    );
    let modes: Vec<_> = seen
        .commands()
        .into_iter()
        .filter(|c| c.0 == dialect::MavCmd::MAV_CMD_DO_SET_MODE)
        .collect();
    assert_eq!(modes.len(), 1);
    assert!(
        seen.texts()
            .iter()
            .any(|t| t == "driftguard: SET_EKF_SOURCE_SET(2) timed_out")
    );
    assert_eq!(
        core.brain().outcomes,
        [Outcome::TimedOut, Outcome::Accepted]
    );
    assert!(
        log.text()
            .contains("\"outcome\":\"timed_out\",\"attempts\":3")
    );
}

// Real time: real UDP sockets (the same 2 s heartbeat timeout on explicit times: the sans-IO tests below).
#[tokio::test]
async fn link_lost_pauses_ticks_and_recovers_on_the_next_heartbeat() {
    let (monitor, peer, _) = links(None, None).await;
    let log = Shared::default();
    let mut core = scripted_core(
        Scripted::new(1_000, vec![]),
        // Longer than the 1 s between the live peer's heartbeats (it answers ours).
        core_config(1_000_000, 2_000_000),
        &log,
        LogLevel::Tick,
    );
    let script = async {
        let mut seen = Seen::default();
        greet(&peer, &mut seen, &mut accept_all).await;
        peer.send(&autopilot_heartbeat()).await.unwrap();
        fly_fixes(&peer, &mut seen, &mut accept_all, 0, 2).await;
        // Heartbeats stop; fixes keep coming (a GCS heartbeat does not count either),
        // until the monitor reports the loss.
        let mut i = 2;
        let gcs = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        let is_lost = |m: &MavMessage| says(m, "link lost");
        let mut lost = false;
        while !lost {
            peer.send_as(gcs, &autopilot_heartbeat()).await.unwrap();
            peer.send(&gps(i, 47.1)).await.unwrap();
            i += 1;
            // Each fix is answered by its tick (ending with the NAMED_VALUE_FLOAT) until
            // the first frame after the timeout, which is answered by the loss report.
            loop {
                let rx = peer.recv().await.unwrap();
                let tick = matches!(rx.message, MavMessage::NAMED_VALUE_FLOAT(_));
                lost = is_lost(&rx.message);
                seen.frames.push((rx.header, rx.message));
                seen.used.push(true);
                if tick || lost {
                    break;
                }
            }
        }
        peer.send(&gps(i, 47.2)).await.unwrap();
        peer.send(&autopilot_heartbeat()).await.unwrap();
        until(&peer, &mut seen, &mut accept_all, |m| {
            says(m, "link recovered")
        })
        .await;
        // Streams are requested again after a recovery.
        until(&peer, &mut seen, &mut accept_all, is_stream_request).await;
        fly_fixes(&peer, &mut seen, &mut accept_all, i + 1, 1).await;
        seen
    };
    let (_, _seen) = session(monitor, &mut core, None, script).await;
    let b = core.brain();
    assert_eq!(
        b.link,
        [LinkState::Connected, LinkState::Lost, LinkState::Connected]
    );
    assert!(core.stats().fixes_while_lost >= 1, "{:?}", core.stats());
    let text = log.text();
    let lost = text.find("\"event\":\"link_lost\"").unwrap();
    let recovered = text.find("\"event\":\"link_recovered\"").unwrap();
    assert!(lost < recovered);
    // Ticks while lost are not run: no decision line between the two events.
    assert!(!text[lost..recovered].contains("\"tick\""), "{text}");
    assert!(text[recovered..].contains("\"tick\""));
}

// Real time: real UDP sockets; a paused clock would jump past the ack and heartbeat timeouts mid-exchange.
#[tokio::test]
async fn junk_unknown_enums_other_systems_bad_values_and_mavlink1_are_survived() {
    let (monitor, peer, monitor_addr) = links(None, None).await;
    let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
    let log = Shared::default();
    let mut core = quiet_core(&log);
    let script = async {
        let mut seen = Seen::default();
        greet(&peer, &mut seen, &mut accept_all).await;
        // Garbage, then a CRC-valid HEARTBEAT whose MAV_TYPE is an unknown enum value.
        raw.send_to(&[0x00, 0xFD, 0x13, 0x37, 0xFF, 0xFE, 0x01], monitor_addr)
            .unwrap();
        raw.send_to(&unknown_enum_heartbeat(), monitor_addr)
            .unwrap();
        // Another vehicle on the same link; an out-of-range fix; a MAVLink 1 fix.
        let other = MavHeader {
            system_id: 2,
            component_id: 1,
            sequence: 0,
        };
        peer.send_as(other, &gps(50, 10.0)).await.unwrap();
        peer.send(&gps(51, 95.0)).await.unwrap();
        let me = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        peer.send_v1_as(me, &gps(52, 47.5)).await.unwrap();
        until(&peer, &mut seen, &mut accept_all, |m| {
            matches!(m, MavMessage::NAMED_VALUE_FLOAT(_))
        })
        .await;
        // Time going backwards (a fix older than the last): rejected before the tick.
        peer.send(&gps(10, 47.3)).await.unwrap();
        fly_fixes(&peer, &mut seen, &mut accept_all, 53, 1).await;
        seen
    };
    let (summary, _) = session(monitor, &mut core, None, script).await;
    assert_eq!(
        core.brain().ticks,
        2,
        "only the V1 fix and the last fix are ticks"
    );
    assert!(summary.shell.invalid_enum >= 1, "{:?}", summary.shell);
    let stats = core.stats();
    assert_eq!(stats.other_system, 1, "{stats:?}");
    assert_eq!(stats.rejected, 1, "out of range: {stats:?}");
    assert_eq!(
        stats.implausible_stamps, 1,
        "time backwards (the vehicle clock's check): {stats:?}"
    );
    assert_eq!(
        core.decode_stats().rejected.len(),
        1,
        "out of range only (stamps are the clock's): {:?}",
        core.decode_stats()
    );
    assert!(
        log.text().contains("\"lat\":47.5"),
        "the MAVLink 1 fix ticked"
    );
}

/// From system 3: the stranger socket it comes from may not claim the vehicle's id
/// (frames with the vehicle's id from another address are dropped by the transport).
fn unknown_enum_heartbeat() -> Vec<u8> {
    let header = MavHeader {
        system_id: 3,
        component_id: 1,
        sequence: 9,
    };
    let mut frame = encode::frame_bytes(
        header,
        driftguard::link::MavlinkVersion::V2,
        &autopilot_heartbeat(),
    )
    .unwrap();
    // MAVLink 2 header is 10 bytes; HEARTBEAT payload: custom_mode u32, then MAV_TYPE.
    frame[10 + 4] = 200; // MAV_TYPE 200: not in the enum
    let crc_at = frame.len() - 2;
    let crc = mavlink::calculate_crc(&frame[1..crc_at], 50); // HEARTBEAT CRC_EXTRA
    frame[crc_at..].copy_from_slice(&crc.to_le_bytes());
    frame
}

// Real time: real UDP sockets; a paused clock would jump past the ack and heartbeat timeouts mid-exchange.
#[tokio::test]
async fn signing_accepts_the_right_key_and_drops_the_rest() {
    let key = SigningKey::from_secret([7; 32]);
    let wrong = SigningKey::from_secret([8; 32]);
    let (monitor, addr) = udpin(link_options(
        Identity::companion(0),
        Some(&key),
        MONITOR_RECV,
    ))
    .await;
    let connect = |k: Option<SigningKey>| {
        udpout(
            addr,
            link_options(Identity::autopilot(1), k.as_ref(), PEER_RECV),
        )
    };
    let unsigned = connect(None).await;
    let forged = connect(Some(wrong)).await;
    let good = connect(Some(key.clone())).await;
    let log = Shared::default();
    let mut core = quiet_core(&log);
    let script = async {
        let mut seen = Seen::default();
        // Unsigned and wrongly signed traffic first: dropped, so nothing connects.
        unsigned.send(&gps(0, 10.0)).await.unwrap();
        unsigned.send(&autopilot_heartbeat()).await.unwrap();
        forged.send(&autopilot_heartbeat()).await.unwrap();
        forged.send(&gps(1, 11.0)).await.unwrap();
        greet(&good, &mut seen, &mut accept_all).await;
        fly_fixes(&good, &mut seen, &mut accept_all, 2, 1).await;
        seen
    };
    let (summary, seen) = session(monitor, &mut core, None, script).await;
    assert!(!seen.frames.is_empty());
    // Only the good peer's frames (heartbeat, 6 acks, 1 fix) reached the core.
    assert_eq!(core.stats().frames, summary.shell.received);
    assert_eq!(core.brain().ticks, 1);
    assert!(
        log.text().contains("\"tick\":1,\"lat\":47.0"),
        "{}",
        log.text()
    );
    assert!(!log.text().contains("\"lat\":1"), "{}", log.text());
}

// Real time: real UDP sockets; a jump of a paused clock would time out acks and change the recorded session.
#[tokio::test]
async fn a_recorded_session_replays_to_the_same_decision_log() {
    let (monitor, peer, _) = links(None, None).await;
    let log = Shared::default();
    let tlog = Shared::default();
    let recorder: Recorder = TlogWriter::new(Box::new(tlog.clone()));
    let brain = Scripted::new(
        4,
        vec![
            Command::SetEkfSourceSet { set: 2 },
            Command::SetMode(CopterMode::Land),
        ],
    );
    let mut core = scripted_core(
        brain.clone(),
        core_config(1_000_000, 3_000_000),
        &log,
        LogLevel::Tick,
    );
    let mut answer = |c: &dialect::COMMAND_LONG_DATA| match c.command {
        dialect::MavCmd::MAV_CMD_SET_EKF_SOURCE_SET => Some(dialect::MavResult::MAV_RESULT_DENIED),
        _ => Some(dialect::MavResult::MAV_RESULT_ACCEPTED),
    };
    let script = async {
        let mut seen = Seen::default();
        greet(&peer, &mut seen, &mut answer).await;
        fly_fixes(&peer, &mut seen, &mut answer, 0, 6).await;
        until(&peer, &mut seen, &mut answer, |m| {
            says(m, "DO_SET_MODE(LAND) accepted")
        })
        .await;
        seen
    };
    let _ = session(monitor, &mut core, Some(recorder), script).await;
    drop(core);
    let live = log.text();
    assert!(live.contains("\"outcome\":\"denied\""), "{live}");

    let replayed = Shared::default();
    let mut again = scripted_core(
        brain,
        core_config(1_000_000, 3_000_000),
        &replayed,
        LogLevel::Tick,
    );
    let bytes = tlog.bytes();
    let mut reader = TlogReader::new(bytes.as_slice());
    let counts = daemon::replay_into(&mut reader, &mut again).unwrap();
    assert!(counts.records > 20, "{counts:?}");
    assert_eq!(reader.skipped().frames(), 0);
    assert_eq!(replayed.text(), live, "byte-identical decision log");
}

// The same timeouts against the sans-IO core on explicit times: no socket, no clock,
// no wait, so the times of the resends and of the loss are exact.

/// The autopilot's header, on every frame handed to the core.
const AUTOPILOT: MavHeader = MavHeader {
    system_id: 1,
    component_id: 1,
    sequence: 0,
};

/// The scripted autopilot against the core: what the core sent, with the time it
/// sent it. Every COMMAND_LONG is answered per `answer` at once, as the live peer
/// does.
struct Rig<A> {
    core: Core<Scripted>,
    answer: A,
    sent: Vec<(u64, MavMessage)>,
}

impl<A: FnMut(&dialect::COMMAND_LONG_DATA) -> Option<dialect::MavResult>> Rig<A> {
    fn frame(&mut self, now_us: u64, header: MavHeader, message: &MavMessage) {
        let mut out = Outbox::default();
        self.core
            .on_frame(
                driftguard::time::MonitorUs::from_us(now_us),
                &(header, message.clone()),
                &mut out,
            )
            .unwrap();
        self.answer_all(now_us, out);
    }

    fn timer(&mut self, now_us: u64) {
        let mut out = Outbox::default();
        self.core
            .on_timer(driftguard::time::MonitorUs::from_us(now_us), &mut out)
            .unwrap();
        self.answer_all(now_us, out);
    }

    fn answer_all(&mut self, now_us: u64, mut out: Outbox) {
        let mut acks = Vec::new();
        for m in out.drain() {
            if let MavMessage::COMMAND_LONG(c) = &m
                && let Some(result) = (self.answer)(c)
            {
                acks.push(ack(c.command, result));
            }
            self.sent.push((now_us, m));
        }
        for a in acks {
            self.frame(now_us, AUTOPILOT, &a);
        }
    }

    /// When each COMMAND_LONG of `command` was sent, and its confirmation.
    fn sends_of(&self, command: dialect::MavCmd) -> Vec<(u64, u8)> {
        self.sent
            .iter()
            .filter_map(|(t, m)| match m {
                MavMessage::COMMAND_LONG(c) if c.command == command => Some((*t, c.confirmation)),
                _ => None,
            })
            .collect()
    }

    /// When the first STATUSTEXT containing `needle` was sent.
    fn said_at(&self, needle: &str) -> Option<u64> {
        self.sent
            .iter()
            .find(|(_, m)| says(m, needle))
            .map(|(t, _)| *t)
    }
}

#[test]
fn on_explicit_times_a_silent_command_is_resent_each_ack_timeout_then_escalated() {
    let log = Shared::default();
    let mut rig = Rig {
        core: escalating_core(&log),
        answer: ignore_ekf_source,
        sent: Vec::new(),
    };
    rig.frame(0, AUTOPILOT, &autopilot_heartbeat());
    assert!(rig.sent.iter().any(|(_, m)| is_stream_request(m)));
    // The alarm tick at 0.2 s, then the 1 Hz timer's work every 10 ms for a second.
    rig.frame(200_000, AUTOPILOT, &gps(0, 47.0));
    for k in 1..=100u64 {
        rig.timer(200_000 + k * 10_000);
    }
    let ekf = rig.sends_of(dialect::MavCmd::MAV_CMD_SET_EKF_SOURCE_SET);
    assert_eq!(
        ekf,
        [(200_000, 0), (250_000, 1), (300_000, 2)],
        "resent one ack timeout apart with confirmation incremented, bounded"
    );
    // Timed out one more ack timeout later; the escalation goes out at that moment.
    assert_eq!(
        rig.said_at("driftguard: SET_EKF_SOURCE_SET(2) timed_out"),
        Some(350_000)
    );
    assert_eq!(
        rig.sends_of(dialect::MavCmd::MAV_CMD_DO_SET_MODE),
        [(350_000, 0)]
    );
    assert_eq!(
        rig.said_at("driftguard: DO_SET_MODE(RTL) accepted"),
        Some(350_000)
    );
    assert_eq!(
        rig.core.brain().outcomes,
        [Outcome::TimedOut, Outcome::Accepted]
    );
    assert!(
        log.text()
            .contains("\"outcome\":\"timed_out\",\"attempts\":3"),
        "{}",
        log.text()
    );
}

#[test]
fn on_explicit_times_the_link_is_lost_one_heartbeat_timeout_after_the_last_heartbeat() {
    let log = Shared::default();
    let mut rig = Rig {
        core: scripted_core(
            Scripted::new(1_000, vec![]),
            core_config(1_000_000, 2_000_000),
            &log,
            LogLevel::Tick,
        ),
        answer: accept_all,
        sent: Vec::new(),
    };
    let gcs = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    // Autopilot heartbeats at 0 and 1 s only; a fix every 200 ms, each behind a GCS
    // heartbeat (which is no sign of the autopilot).
    rig.frame(0, AUTOPILOT, &autopilot_heartbeat());
    for i in 1..=20u64 {
        let t = i * 200_000;
        if t == 1_000_000 {
            rig.frame(t, AUTOPILOT, &autopilot_heartbeat());
        }
        rig.frame(t, gcs, &autopilot_heartbeat());
        rig.frame(t, AUTOPILOT, &gps(i, 47.1));
    }
    // Lost at 3 s, exactly the 2 s timeout after the last heartbeat: the fixes from
    // then on (3.0 s to 4.0 s) are not ticks.
    assert_eq!(
        rig.said_at("driftguard: link lost, detectors paused"),
        Some(3_000_000)
    );
    assert_eq!(rig.core.link_state(), LinkState::Lost);
    assert_eq!(
        rig.core.stats().fixes_while_lost,
        6,
        "{:?}",
        rig.core.stats()
    );
    assert_eq!(rig.core.brain().ticks, 14);
    // While lost, GNSS_INTEGRITY says unknown.
    rig.timer(4_050_000);
    let integrity: Vec<_> = rig
        .sent
        .iter()
        .filter_map(|(t, m)| match m {
            MavMessage::GNSS_INTEGRITY(g) if *t == 4_050_000 => Some(g.spoofing_state),
            _ => None,
        })
        .collect();
    assert_eq!(
        integrity,
        [dialect::GpsSpoofingState::GPS_SPOOFING_STATE_UNKNOWN]
    );
    // The next heartbeat recovers the link, the streams are requested again, and the
    // next fix is a tick.
    let before = rig.sent.len();
    rig.frame(4_100_000, AUTOPILOT, &autopilot_heartbeat());
    rig.frame(4_200_000, AUTOPILOT, &gps(21, 47.2));
    assert_eq!(rig.said_at("driftguard: link recovered"), Some(4_100_000));
    assert!(rig.sent[before..].iter().any(|(_, m)| is_stream_request(m)));
    assert_eq!(
        rig.core.brain().link,
        [LinkState::Connected, LinkState::Lost, LinkState::Connected]
    );
    assert_eq!(rig.core.brain().ticks, 15);
    let text = log.text();
    let lost = text.find("\"event\":\"link_lost\"").unwrap();
    let recovered = text.find("\"event\":\"link_recovered\"").unwrap();
    assert!(lost < recovered);
    assert!(text[lost..].contains("\"silent_us\":2000000"), "{text}");
    assert!(
        text[recovered..].contains("\"outage_us\":3100000"),
        "{text}"
    );
    // Ticks while lost are not run: no decision line between the two events.
    assert!(!text[lost..recovered].contains("\"tick\""), "{text}");
    assert!(text[recovered..].contains("\"tick\":15"), "{text}");
}

#[test]
fn on_explicit_times_a_failsafe_lost_in_an_outage_goes_again_when_the_link_returns() {
    // Defect: when every retry of SET_EKF_SOURCE_SET fell in an outage the command
    // ended `timed_out` and was never sent again: the vehicle stayed on GNSS under
    // attack. Now nothing is resent or timed out while the link is lost, and on its
    // return the command goes again with a fresh set of attempts.
    let up = std::rc::Rc::new(std::cell::Cell::new(true));
    let link = std::rc::Rc::clone(&up);
    let log = Shared::default();
    let mut rig = Rig {
        core: scripted_core(
            Scripted::new(
                1,
                vec![
                    Command::SetEkfSourceSet { set: 2 },
                    Command::SetMode(CopterMode::Rtl),
                ],
            ),
            core_config(400_000, 1_000_000),
            &log,
            LogLevel::Event,
        ),
        answer: move |_c: &dialect::COMMAND_LONG_DATA| {
            link.get()
                .then_some(dialect::MavResult::MAV_RESULT_ACCEPTED)
        },
        sent: Vec::new(),
    };
    rig.frame(0, AUTOPILOT, &autopilot_heartbeat());
    // The outage starts with the alarm tick: nothing answers, no heartbeat.
    up.set(false);
    rig.frame(200_000, AUTOPILOT, &gps(0, 47.0));
    for k in 1..=56u64 {
        rig.timer(200_000 + k * 50_000);
    }
    assert_eq!(rig.core.link_state(), LinkState::Lost);
    // The link returns at 3.0 s.
    up.set(true);
    rig.frame(3_000_000, AUTOPILOT, &autopilot_heartbeat());
    assert_eq!(
        rig.sends_of(dialect::MavCmd::MAV_CMD_SET_EKF_SOURCE_SET),
        [(200_000, 0), (600_000, 1), (3_000_000, 2)],
        "one resend before the loss, none during it, one on the link's return"
    );
    assert_eq!(rig.core.brain().outcomes, [Outcome::Accepted]);
    assert!(
        rig.sends_of(dialect::MavCmd::MAV_CMD_DO_SET_MODE)
            .is_empty()
    );
    assert!(!log.text().contains("timed_out"), "{}", log.text());
}

#[test]
fn on_explicit_times_home_is_asked_for_until_it_comes_and_unknown_is_said_meanwhile() {
    // Defect: one lost HOME_POSITION (or a stream request timing out three times)
    // left the monitor with no tick for the whole flight while it reported
    // GNSS_INTEGRITY NOT_SPOOFED every second.
    let log = Shared::default();
    let mut rig = Rig {
        core: scripted_core(
            Scripted::new(1_000, vec![]),
            core_config(1_000_000, 3_000_000),
            &log,
            LogLevel::Event,
        ),
        // The autopilot never answers REQUEST_MESSAGE (lost on the way).
        answer: |c: &dialect::COMMAND_LONG_DATA| {
            (c.command != dialect::MavCmd::MAV_CMD_REQUEST_MESSAGE)
                .then_some(dialect::MavResult::MAV_RESULT_ACCEPTED)
        },
        sent: Vec::new(),
    };
    for k in 0..=300u64 {
        let now = k * 100_000;
        if k % 10 == 0 {
            rig.frame(now, AUTOPILOT, &autopilot_heartbeat());
        }
        rig.timer(now);
    }
    let home: Vec<_> = rig
        .sends_of(dialect::MavCmd::MAV_CMD_REQUEST_MESSAGE)
        .into_iter()
        .map(|(t, _)| t)
        .collect();
    assert!(
        home.len() > 3,
        "asked again after the first 3 attempts: {home:?}"
    );
    assert_eq!(
        rig.sent
            .iter()
            .filter(|(_, m)| says(m, "not monitoring: no HOME_POSITION yet"))
            .count(),
        1
    );
    let unknown = rig.sent.iter().all(|(_, m)| match m {
        MavMessage::GNSS_INTEGRITY(g) => {
            g.spoofing_state == dialect::GpsSpoofingState::GPS_SPOOFING_STATE_UNKNOWN
        }
        _ => true,
    });
    assert!(unknown, "never NOT_SPOOFED for a vehicle it cannot tick");
    assert!(
        log.text().contains(r#""event":"not_monitoring""#),
        "{}",
        log.text()
    );
}
