//! The tokio transport over loopback UDP on ephemeral ports (`127.0.0.1:0`), with a
//! deadline on every wait and no sleeps: identities, the udpin "no peer yet" send,
//! junk and unknown-enum frames, MAVLink 1, and MAVLink 2 signing.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{PtyPair, expect_text, link_options, udpin, udpout, within};

use std::net::UdpSocket;
use std::time::Duration;

use driftguard::link::encode;
use driftguard::link::telemetry::{Decoded, TelemetryDecoder};
use driftguard::link::transport::{ErrorClass, Link, LinkError, LinkOptions, SigningKey};
use driftguard::link::vocab::{Identity, Severity};
use driftguard::link::vocab::{TargetSystem, Telemetry};
use driftguard::link::{MavMessage, MavlinkVersion, dialect};

/// Every test as a whole must finish within this (each receive is bounded too).
const DEADLINE: Duration = Duration::from_secs(20);
/// The bound on each receive.
const RECV: Duration = Duration::from_secs(5);

fn statustext(text: &str) -> MavMessage {
    encode::statustext(Severity::Info, text, 0)
        .unwrap()
        .remove(0)
}

#[tokio::test]
async fn udpin_answers_only_after_hearing_its_peer() {
    within(DEADLINE, async {
        let vehicle = Identity::autopilot(1);
        let (sitl, addr) = udpin(link_options(vehicle, None, RECV)).await;
        // No peer heard yet: the crate writes 0 bytes, which is not a send.
        let err = sitl.send(&encode::heartbeat()).await.unwrap_err();
        assert!(matches!(err, LinkError::NothingSent), "{err:?}");
        assert_eq!(err.class(), ErrorClass::Transient);

        let companion = udpout(addr, link_options(Identity::companion(1), None, RECV)).await;
        let sent = companion.send(&encode::heartbeat()).await.unwrap();
        assert_eq!(sent.bytes, sent.frame.len());
        let got = sitl.recv().await.unwrap();
        assert_eq!((got.header.system_id, got.header.component_id), (1, 191));
        assert_eq!(got.version, MavlinkVersion::V2);
        assert_eq!(got.frame, sent.frame, "raw frame kept for recording");
        let MavMessage::HEARTBEAT(hb) = &got.message else {
            panic!("{:?}", got.message)
        };
        assert_eq!(hb.base_mode.bits(), 0);

        // Now the SITL knows its peer and can answer as the autopilot.
        let ack = MavMessage::COMMAND_ACK(dialect::COMMAND_ACK_DATA {
            command: dialect::MavCmd::MAV_CMD_SET_EKF_SOURCE_SET,
            result: dialect::MavResult::MAV_RESULT_ACCEPTED,
            progress: 0,
            result_param2: 0,
            target_system: 1,
            target_component: 191,
        });
        sitl.send(&ack).await.unwrap();
        let back = companion.recv().await.unwrap();
        assert_eq!((back.header.system_id, back.header.component_id), (1, 1));
        let mut decoder = TelemetryDecoder::new(TargetSystem::Fixed(1));
        let Ok(Decoded::Telemetry(Telemetry::CommandAck(a))) =
            decoder.decode(&back.header, &back.message)
        else {
            panic!("expected an ack");
        };
        assert_eq!(
            a.command_id,
            driftguard::link::vocab::MAV_CMD_SET_EKF_SOURCE_SET
        );
        // Our own sequence counter numbers the frames.
        let s2 = companion.send(&encode::heartbeat()).await.unwrap();
        assert_eq!(s2.frame[4], sent.frame[4].wrapping_add(1));
    })
    .await;
}

#[tokio::test]
async fn junk_unknown_enums_and_mavlink1_are_survived() {
    within(DEADLINE, async {
        let (link, addr) = udpin(link_options(Identity::companion(1), None, RECV)).await;
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
        // One datagram: garbage, a CRC-valid HEARTBEAT whose MAV_TYPE byte (250) is no
        // enum value, then a MAVLink 1 heartbeat from the autopilot.
        let mut bad = encode::frame_bytes(
            Identity::autopilot(1).header(7),
            MavlinkVersion::V2,
            &encode::heartbeat(),
        )
        .unwrap();
        bad[10 + 4] = 250;
        let crc_at = bad.len() - 2;
        let crc = mavlink::calculate_crc(&bad[1..crc_at], 50);
        bad[crc_at..].copy_from_slice(&crc.to_le_bytes());
        let v1 = encode::frame_bytes(
            Identity::autopilot(1).header(8),
            MavlinkVersion::V1,
            &statustext("mavlink one"),
        )
        .unwrap();
        let mut datagram = vec![0x00, 0xFD, 0x55, 0xFE, 0x13, 0x37];
        datagram.extend_from_slice(&bad);
        datagram.extend_from_slice(&v1);
        raw.send_to(&datagram, addr).unwrap();

        let first = link.recv().await.unwrap_err();
        assert!(
            matches!(
                first,
                LinkError::Parse {
                    message_id: 0,
                    invalid_enum: true,
                    ..
                }
            ),
            "{first:?}"
        );
        assert_eq!(first.class(), ErrorClass::Transient);
        let second = link.recv().await.unwrap();
        assert_eq!(second.version, MavlinkVersion::V1);
        assert_eq!(expect_text(&second.message), "mavlink one");
        // An empty datagram is passing on UDP, not a closed link.
        raw.send_to(&[], addr).unwrap();
        raw.send_to(
            &encode::frame_bytes(
                Identity::autopilot(1).header(9),
                MavlinkVersion::V2,
                &statustext("still here"),
            )
            .unwrap(),
            addr,
        )
        .unwrap();
        let mut texts = Vec::new();
        for _ in 0..3 {
            match link.recv().await {
                Ok(r) => {
                    texts.push(expect_text(&r.message));
                    break;
                }
                Err(e) => assert_ne!(e.class(), ErrorClass::Fatal, "{e:?}"),
            }
        }
        assert_eq!(texts, ["still here"]);
    })
    .await;
}

/// On tokio's paused clock: nothing is ever sent to this socket, so the clock jumps
/// straight to the receive timeout (no datagram in flight for it to overtake).
#[tokio::test(start_paused = true)]
async fn a_quiet_link_times_out_silently() {
    within(DEADLINE, async {
        let (link, _) = udpin(link_options(
            Identity::companion(1),
            None,
            Duration::from_millis(50),
        ))
        .await;
        let err = link.recv().await.unwrap_err();
        assert!(matches!(err, LinkError::RecvTimeout { timeout_ms: 50 }));
        assert_eq!(err.class(), ErrorClass::Silent);
    })
    .await;
}

#[tokio::test]
async fn signing_accepts_the_right_key_and_drops_the_rest() {
    within(DEADLINE, async {
        let key = SigningKey::from_secret([0x5A; 32]);
        let wrong = SigningKey::from_secret([0xA5; 32]);
        let (monitor, addr) = udpin(link_options(Identity::companion(1), Some(&key), RECV)).await;
        let unsigned = udpout(addr, link_options(Identity::autopilot(1), None, RECV)).await;
        let forger = udpout(
            addr,
            link_options(Identity::autopilot(1), Some(&wrong), RECV),
        )
        .await;
        let good = udpout(addr, link_options(Identity::autopilot(1), Some(&key), RECV)).await;

        unsigned.send(&statustext("unsigned")).await.unwrap();
        forger.send(&statustext("wrong key")).await.unwrap();
        let sent = good.send(&statustext("signed")).await.unwrap();
        assert_eq!(sent.frame[2] & 0x01, 0x01, "the frame carries a signature");
        assert_eq!(sent.frame.len(), 10 + usize::from(sent.frame[1]) + 2 + 13);

        let got = monitor.recv().await.unwrap();
        assert_eq!(expect_text(&got.message), "signed");
        assert_eq!(got.frame, sent.frame);

        // The monitor answers the vehicle (the address of its signed autopilot
        // HEARTBEAT) and signs its answers, and the keyed peer accepts them.
        good.send(&encode::heartbeat()).await.unwrap();
        monitor.recv().await.unwrap();
        monitor.send(&statustext("reply")).await.unwrap();
        assert_eq!(expect_text(&good_recv(&good).await), "reply");
    })
    .await;
}

async fn good_recv(link: &Link) -> MavMessage {
    link.recv().await.unwrap().message
}

#[tokio::test]
async fn bad_addresses_are_one_fatal_error() {
    within(DEADLINE, async {
        let err = Link::connect("carrier-pigeon:1", LinkOptions::new(Identity::companion(1)))
            .await
            .unwrap_err();
        let LinkError::BadAddress { address, .. } = &err else {
            panic!("{err:?}")
        };
        assert_eq!(address, "carrier-pigeon:1");
        assert_eq!(err.class(), ErrorClass::Fatal);
    })
    .await;
}

#[tokio::test]
async fn tcp_links_carry_frames_and_a_closed_peer_is_fatal() {
    within(DEADLINE, async {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let out = format!("tcpout:{}", listener.local_addr().unwrap());
        let (server, client) = tokio::join!(
            Link::from_tcp_listener(listener, link_options(Identity::autopilot(1), None, RECV)),
            Link::connect(&out, link_options(Identity::companion(1), None, RECV)),
        );
        let (server, client) = (server.unwrap(), client.unwrap());
        client.send(&statustext("over tcp")).await.unwrap();
        let got = server.recv().await.unwrap();
        assert_eq!(expect_text(&got.message), "over tcp");
        assert_eq!(got.header.component_id, 191);
        drop(client);
        let err = server.recv().await.unwrap_err();
        assert_eq!(err.class(), ErrorClass::Fatal, "{err:?}");
    })
    .await;
}

/// `serial:PORT:BAUD` over a pseudo-terminal pair bridged by a small Python helper
/// (standard library only; skipped with a message if `python3` is absent).
#[tokio::test]
async fn serial_links_work_over_a_pty_pair() {
    let Some(pty) = PtyPair::spawn() else {
        return;
    };
    within(DEADLINE, async {
        let a = Link::connect(
            &format!("serial:{}:115200", pty.a),
            link_options(Identity::companion(1), None, RECV),
        )
        .await
        .unwrap();
        let b = Link::connect(
            &format!("serial:{}:115200", pty.b),
            link_options(Identity::autopilot(1), None, RECV),
        )
        .await
        .unwrap();
        assert_eq!(a.kind(), driftguard::link::transport::TransportKind::Serial);
        a.send(&encode::heartbeat()).await.unwrap();
        let got = b.recv().await.unwrap();
        assert!(matches!(got.message, MavMessage::HEARTBEAT(_)));
        assert_eq!(got.header.component_id, 191);
        b.send(&statustext("over serial")).await.unwrap();
        assert_eq!(expect_text(&a.recv().await.unwrap().message), "over serial");
    })
    .await;
}

/// The daemon shares one link between its receive and send tasks (`Arc<Link>`).
#[test]
fn a_link_can_be_shared_between_tasks() {
    fn shareable<T: Send + Sync + 'static>() {}
    shareable::<Link>();
}

/// The command protocol over a real link: the autopilot ignores the first
/// transmission and acknowledges the resend (confirmation 1). The tracker's clock is
/// manual; only the frames travel over loopback UDP.
#[tokio::test]
async fn a_lost_command_is_resent_and_then_acknowledged() {
    use driftguard::link::command::{CommandConfig, CommandTracker, Event};
    use driftguard::link::vocab::{Command, Outcome, Target};
    within(DEADLINE, async {
        let (sitl, addr) = udpin(link_options(Identity::autopilot(1), None, RECV)).await;
        let companion = udpout(addr, link_options(Identity::companion(1), None, RECV)).await;
        let mut tracker = CommandTracker::new(companion.identity(), CommandConfig::default());
        let mut decoder = TelemetryDecoder::new(TargetSystem::Fixed(1));

        let tx = tracker
            .submit(
                driftguard::time::MonitorUs::from_us(0),
                Target::autopilot(1),
                Command::SetEkfSourceSet { set: 2 },
            )
            .unwrap();
        let (_, c) = relay(&companion, &sitl, &tx).await;
        assert_eq!((c.confirmation, c.param1), (0, 2.0)); // "lost": no ack

        let mut events = Vec::new();
        tracker.poll(driftguard::time::MonitorUs::from_us(1_000_000), &mut events);
        let [Event::Transmit(resend)] = events[..] else {
            panic!("{events:?}")
        };
        let (header, c) = relay(&companion, &sitl, &resend).await;
        assert_eq!(c.confirmation, 1);
        sitl.send(&MavMessage::COMMAND_ACK(dialect::COMMAND_ACK_DATA {
            command: c.command,
            result: dialect::MavResult::MAV_RESULT_ACCEPTED,
            progress: 0,
            result_param2: 0,
            target_system: header.system_id as u8,
            target_component: header.component_id,
        }))
        .await
        .unwrap();

        let rx = companion.recv().await.unwrap();
        let Ok(Decoded::Telemetry(Telemetry::CommandAck(ack))) =
            decoder.decode(&rx.header, &rx.message)
        else {
            panic!("{:?}", rx.message)
        };
        let done = tracker
            .on_ack(driftguard::time::MonitorUs::from_us(1_200_000), &ack)
            .unwrap();
        assert_eq!((done.outcome, done.attempts), (Outcome::Accepted, 2));
        assert_eq!(tracker.in_flight_count(), 0);
    })
    .await;
}

/// Send `tx` as a COMMAND_LONG from `from`; receive it at `to`.
async fn relay(
    from: &Link,
    to: &Link,
    tx: &driftguard::link::command::Transmit,
) -> (driftguard::link::MavHeader, dialect::COMMAND_LONG_DATA) {
    from.send(&encode::command_long(
        tx.target,
        &tx.command,
        tx.confirmation,
    ))
    .await
    .unwrap();
    let got = to.recv().await.unwrap();
    let MavMessage::COMMAND_LONG(c) = got.message else {
        panic!("{:?}", got.message)
    };
    (got.header, c)
}

/// Regression: a datagram of junk ending in a stray frame start (0xFE for
/// MAVLink 1, 0xFD for MAVLink 2) must not swallow the next datagram's frame — each
/// datagram is parsed on its own.
#[tokio::test]
async fn junk_ending_in_a_frame_start_does_not_eat_the_next_datagram() {
    within(DEADLINE, async {
        let (link, addr) = udpin(link_options(Identity::companion(1), None, RECV)).await;
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut skipped = 0;
        for (seq, magic) in [(1u8, 0xFEu8), (2, 0xFD)] {
            let junk = [0x13, 0x37, 0x00, magic];
            raw.send_to(&junk, addr).unwrap();
            let hb = encode::frame_bytes(
                Identity::autopilot(1).header(seq),
                MavlinkVersion::V2,
                &encode::heartbeat(),
            )
            .unwrap();
            raw.send_to(&hb, addr).unwrap();
            let got = link.recv().await.unwrap();
            assert!(
                matches!(got.message, MavMessage::HEARTBEAT(_)),
                "{:?}",
                got.message
            );
            assert_eq!(got.header.sequence, seq);
            assert_eq!(got.frame, hb);
            skipped += junk.len() as u64;
            assert_eq!(link.skipped_bytes(), skipped, "junk counted");
        }
    })
    .await;
}

/// Regression: a truncated frame at the end of one datagram is dropped, not
/// completed by the bytes of the next datagram; both datagrams' whole frames arrive.
#[tokio::test]
async fn a_truncated_frame_is_never_completed_by_the_next_datagram() {
    within(DEADLINE, async {
        let (link, addr) = udpin(link_options(Identity::companion(1), None, RECV)).await;
        let out = udpout(addr, link_options(Identity::autopilot(1), None, RECV)).await;
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
        let first = encode::frame_bytes(
            Identity::autopilot(1).header(1),
            MavlinkVersion::V1,
            &statustext("first"),
        )
        .unwrap();
        let second = encode::frame_bytes(
            Identity::autopilot(1).header(2),
            MavlinkVersion::V2,
            &statustext("second"),
        )
        .unwrap();
        // Datagram 1: a whole MAVLink 1 frame, then the first half of `second`.
        let mut d1 = first.clone();
        d1.extend_from_slice(&second[..second.len() / 2]);
        raw.send_to(&d1, addr).unwrap();
        // Datagram 2: the rest of `second` (must NOT complete it), then a whole frame.
        let mut d2 = second[second.len() / 2..].to_vec();
        // In between, a whole frame from another peer.
        out.send(&statustext("third")).await.unwrap();
        d2.extend_from_slice(&second);
        raw.send_to(&d2, addr).unwrap();
        let mut texts = Vec::new();
        for _ in 0..3 {
            texts.push(expect_text(&link.recv().await.unwrap().message));
        }
        assert_eq!(texts, ["first", "third", "second"]);
        // The two halves of the split frame, and nothing else, were skipped.
        assert_eq!(link.skipped_bytes(), second.len() as u64);
    })
    .await;
}

/// The reply address of a `udpin` link follows the last datagram holding a valid
/// frame, not a stranger's junk.
#[tokio::test]
async fn junk_from_a_stranger_does_not_redirect_udpin_replies() {
    within(DEADLINE, async {
        let (link, addr) = udpin(link_options(Identity::companion(1), None, RECV)).await;
        let peer = udpout(addr, link_options(Identity::autopilot(1), None, RECV)).await;
        peer.send(&encode::heartbeat()).await.unwrap();
        link.recv().await.unwrap();
        let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
        stranger.send_to(&[0xFD, 0x09, 0x00], addr).unwrap();
        // A frame from the peer behind the junk: still answered to the peer.
        peer.send(&statustext("after junk")).await.unwrap();
        assert_eq!(
            expect_text(&link.recv().await.unwrap().message),
            "after junk"
        );
        link.send(&statustext("reply")).await.unwrap();
        assert_eq!(expect_text(&peer.recv().await.unwrap().message), "reply");
    })
    .await;
}

/// Defect: on `udpin` the monitor answered the last sender: one valid frame from
/// another socket, even of another system, redirected its heartbeats, reports and
/// commands to the stranger. Now a companion's `udpin` answers only the address the
/// vehicle's autopilot HEARTBEAT comes from.
#[tokio::test]
async fn strangers_on_the_link_receive_nothing() {
    within(DEADLINE, async {
        let (link, addr) = udpin(link_options(Identity::companion(1), None, RECV)).await;
        // Strangers first: another system's autopilot, and a GCS of our system.
        let other = udpout(addr, link_options(Identity::autopilot(2), None, RECV)).await;
        let gcs = udpout(
            addr,
            link_options(
                Identity {
                    system_id: 1,
                    component_id: 190,
                },
                None,
                RECV,
            ),
        )
        .await;
        other.send(&encode::heartbeat()).await.unwrap();
        gcs.send(&encode::heartbeat()).await.unwrap();
        link.recv().await.unwrap();
        link.recv().await.unwrap();
        let err = link.send(&statustext("to nobody")).await.unwrap_err();
        assert!(matches!(err, LinkError::NothingSent), "{err:?}");
        // The vehicle's autopilot: pinned.
        let vehicle = udpout(addr, link_options(Identity::autopilot(1), None, RECV)).await;
        vehicle.send(&encode::heartbeat()).await.unwrap();
        link.recv().await.unwrap();
        // A flood of the strangers' heartbeats and statustexts, and a spoofer
        // repeating the vehicle's own heartbeat from elsewhere while the vehicle still
        // beats, change nothing.
        let spoofer = udpout(addr, link_options(Identity::autopilot(1), None, RECV)).await;
        for _ in 0..50 {
            other.send(&encode::heartbeat()).await.unwrap();
            gcs.send(&statustext("me")).await.unwrap();
            spoofer.send(&encode::heartbeat()).await.unwrap();
        }
        // The other system's 50 frames are delivered (the core counts them, serves
        // none); the spoofer's and the GCS's 100, claiming the vehicle's system id from
        // other addresses, are dropped by the transport and their bytes counted as
        // skipped (a GCS uses its own system id, 255 by convention).
        let skipped = link.skipped_bytes();
        for _ in 0..50 {
            link.recv().await.unwrap();
        }
        let more = tokio::time::timeout(Duration::from_millis(200), link.recv()).await;
        assert!(
            !matches!(more, Ok(Ok(_))),
            "a spoofer's frame was delivered: {more:?}"
        );
        assert!(
            link.skipped_bytes() > skipped,
            "the spoofer's frames counted"
        );
        link.send(&statustext("for the vehicle")).await.unwrap();
        assert_eq!(
            expect_text(&vehicle.recv().await.unwrap().message),
            "for the vehicle"
        );
        for stranger in [&other, &gcs, &spoofer] {
            let r = tokio::time::timeout(Duration::from_millis(200), stranger.recv()).await;
            assert!(!matches!(r, Ok(Ok(_))), "a stranger received {r:?}");
        }
    })
    .await;
}
