//! Issue 11, defect 7: signing across restarts, and key files.
//!
//! - Signed frames captured before a restart are rejected after it: a signed peer
//!   talks to a monitor-side link, whose signing timestamps go through the state file
//!   (`driftguard::daemon::state`) into a fresh link (the restarted process); the
//!   captured frames, re-sent byte for byte, are dropped; fresh ones pass; and the
//!   restarted link signs above every timestamp it used before. And end to end: the
//!   real `driftguard monitor` (signed, with a state file) is killed with SIGKILL and
//!   restarted; the vehicle's heartbeats captured before do not connect it, fresh
//!   ones do (once past the crash margin), and a SIGTERM saves a clean state.
//! - Bad key files are refused by `driftguard monitor` with the right line: group or
//!   world readable, a 32-character passphrase, the wrong number of hex characters,
//!   binary of the wrong length.
//!
//! Loopback UDP on ephemeral ports; every receive is bounded.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{TempDir, driftguard, link_options, output_within, udpin, udpout};

use std::time::Duration;

use driftguard::daemon::state::StateStore;
use driftguard::link::MavMessage;
use driftguard::link::dialect;
use driftguard::link::transport::{Link, LinkError, SigningKey, signing_units};
use driftguard::link::vocab::Identity;

const RECV: Duration = Duration::from_millis(300);

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(dialect::HEARTBEAT_DATA {
        custom_mode: 4,
        mavtype: dialect::MavType::MAV_TYPE_QUADROTOR,
        autopilot: dialect::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: dialect::MavModeFlag::empty(),
        system_status: dialect::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// The signing timestamp of a signed MAVLink 2 frame (the 6 bytes after its link id).
fn signed_ts(frame: &[u8]) -> u64 {
    let at = frame.len() - 12;
    let mut b = [0u8; 8];
    b[..6].copy_from_slice(&frame[at..at + 6]);
    u64::from_le_bytes(b)
}

async fn received(link: &Link) -> usize {
    let mut n = 0;
    loop {
        match link.recv().await {
            Ok(_) => n += 1,
            Err(LinkError::RecvTimeout { .. }) => return n,
            Err(e) => panic!("{e}"),
        }
    }
}

#[tokio::test]
async fn signed_frames_captured_before_a_restart_are_rejected_after_it() {
    let dir = TempDir::new("signing-restart");
    let state = dir.join("state.json");
    let key = SigningKey::from_secret([5; 32]);
    let opts = |id| link_options(id, Some(&key), RECV);

    // Before the restart: the vehicle's signed frames are accepted; an eavesdropper
    // keeps copies of them.
    let (monitor, addr) = udpin(opts(Identity::companion(1))).await;
    let vehicle = udpout(addr, opts(Identity::autopilot(1))).await;
    let mut captured = Vec::new();
    for _ in 0..5 {
        captured.push(vehicle.send(&heartbeat()).await.unwrap().frame);
    }
    assert_eq!(received(&monitor).await, 5);
    // The monitor answers once (it signs too).
    let ours = monitor.send(&heartbeat()).await.unwrap().frame;
    let store = StateStore::open(&state).unwrap();
    store
        .set_signing(monitor.signing_timestamps(false))
        .unwrap();
    drop(monitor);

    // The restarted process: a fresh link on the same port, the state file restored
    // as `driftguard monitor` does (no margin here: the save was the last word).
    let socket = std::net::UdpSocket::bind(addr).unwrap();
    let restarted = Link::from_udp_socket(socket, true, opts(Identity::companion(1)))
        .await
        .unwrap();
    let saved = StateStore::open(&state)
        .unwrap()
        .snapshot()
        .signing
        .unwrap();
    assert_eq!(saved.streams.len(), 1, "{saved:?}");
    restarted.restore_signing(&saved, 0);

    let replayer = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    for frame in &captured {
        replayer.send_to(frame, addr).unwrap();
    }
    assert_eq!(
        received(&restarted).await,
        0,
        "a captured frame was accepted"
    );
    assert_eq!(restarted.replays_rejected(), 5);
    // The vehicle's next frame is fresh: accepted.
    vehicle.send(&heartbeat()).await.unwrap();
    assert_eq!(received(&restarted).await, 1);
    // And what the restarted monitor signs is above what it signed before.
    let after = restarted.send(&heartbeat()).await.unwrap().frame;
    assert!(signed_ts(&after) > signed_ts(&ours));
}

#[tokio::test]
async fn after_a_crash_the_margin_covers_frames_accepted_since_the_last_save() {
    let key = SigningKey::from_secret([6; 32]);
    let opts = |id| link_options(id, Some(&key), RECV);
    let (monitor, addr) = udpin(opts(Identity::companion(1))).await;
    let vehicle = udpout(addr, opts(Identity::autopilot(1))).await;
    vehicle.send(&heartbeat()).await.unwrap();
    assert_eq!(received(&monitor).await, 1);
    // The periodic save, then more frames before the crash (not saved).
    let saved = monitor.signing_timestamps(false).unwrap();
    let mut unsaved = Vec::new();
    for _ in 0..3 {
        unsaved.push(vehicle.send(&heartbeat()).await.unwrap().frame);
    }
    assert_eq!(received(&monitor).await, 3);
    drop(monitor);

    let socket = std::net::UdpSocket::bind(addr).unwrap();
    let restarted = Link::from_udp_socket(socket, true, opts(Identity::companion(1)))
        .await
        .unwrap();
    restarted.restore_signing(&saved, signing_units(Duration::from_secs(10)));
    let replayer = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    for frame in &unsaved {
        replayer.send_to(frame, addr).unwrap();
    }
    assert_eq!(received(&restarted).await, 0);
    assert_eq!(restarted.replays_rejected(), 3);
}

/// Write `content` with `mode` and run the monitor on it: its error line.
fn refused(dir: &TempDir, name: &str, content: &[u8], mode: u32) -> String {
    use std::os::unix::fs::PermissionsExt as _;
    let path = dir.join(name);
    std::fs::write(&path, content).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode)).unwrap();
    // Bounded: a key that is wrongly accepted leaves the monitor running.
    let out = output_within(
        driftguard()
            .args(["monitor", "--connect", "udpin:127.0.0.1:0", "--signing-key"])
            .arg(&path),
        Duration::from_secs(30),
    );
    assert!(!out.ok, "{name} was accepted: {}", out.stdout);
    let line = out.stderr.trim().to_owned();
    assert_eq!(line.lines().count(), 1, "{line}");
    assert!(line.contains(&path.display().to_string()), "{line}");
    line
}

#[test]
fn bad_key_files_are_refused_with_a_line_saying_which() {
    let dir = TempDir::new("signing-keys");
    let hex = b"00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff\n";

    let line = refused(&dir, "readable.key", hex, 0o644);
    assert!(
        line.contains("mode 0644") && line.contains("chmod 600"),
        "{line}"
    );
    let line = refused(&dir, "group.key", hex, 0o640);
    assert!(line.contains("mode 0640"), "{line}");

    let line = refused(
        &dir,
        "passphrase.key",
        b"correct horse battery staple 42",
        0o600,
    );
    assert!(line.contains("31 characters of text"), "{line}");
    let line = refused(
        &dir,
        "passphrase32.key",
        b"correct horse battery staple 123",
        0o600,
    );
    assert!(
        line.contains("32 characters of text")
            && line.contains("passphrase")
            && line.contains("sha256sum"),
        "{line}"
    );
    let line = refused(&dir, "short-hex.key", &hex[..63], 0o600);
    assert!(line.contains("63 hexadecimal characters"), "{line}");
    let line = refused(&dir, "binary.key", &[0u8, 0xFF, 3, 4, 5], 0o600);
    assert!(line.contains("5 bytes of binary data"), "{line}");
}

/// The real monitor, signed, with a state file, on `udpout` to `vehicle`.
fn signed_monitor(vehicle: std::net::SocketAddr, dir: &TempDir) -> std::process::Child {
    driftguard()
        .args(["monitor", "--connect"])
        .arg(format!("udpout:{vehicle}"))
        .args(["--target-system", "1", "--signing-key"])
        .arg(dir.join("k.key"))
        .arg("--state-file")
        .arg(dir.join("state.json"))
        .arg("--decision-log")
        .arg(dir.join("d.jsonl"))
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap()
}

/// Datagrams from the monitor until `until` holds or the deadline passes (each read
/// bounded by the socket's timeout); returns the sender of the last one.
fn from_monitor(
    vehicle: &std::net::UdpSocket,
    deadline: std::time::Instant,
    mut until: impl FnMut(std::net::SocketAddr) -> bool,
) -> std::net::SocketAddr {
    let mut buf = [0u8; 2048];
    loop {
        assert!(std::time::Instant::now() < deadline, "deadline");
        if let Ok((_, from)) = vehicle.recv_from(&mut buf)
            && until(from)
        {
            return from;
        }
    }
}

// Current thread: the blocking reads of the plain vehicle socket stall nothing
// (the signer link has no background task).
#[tokio::test]
async fn the_restarted_monitor_binary_rejects_frames_captured_before_its_kill_9() {
    use std::os::unix::fs::PermissionsExt as _;
    use std::time::Instant;
    let dir = TempDir::new("signing-binary-restart");
    let key = SigningKey::from_secret([0x42; 32]);
    let keyfile = dir.join("k.key");
    std::fs::write(&keyfile, "42".repeat(32) + "\n").unwrap();
    std::fs::set_permissions(&keyfile, std::fs::Permissions::from_mode(0o600)).unwrap();
    let (log, state) = (dir.join("d.jsonl"), dir.join("state.json"));
    let text = |p: &std::path::Path| std::fs::read_to_string(p).unwrap_or_default();

    // The vehicle: a plain socket; its signed frames come from a signer link.
    let vehicle = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    vehicle
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let sink = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let signer = udpout(
        sink.local_addr().unwrap(),
        link_options(Identity::autopilot(1), Some(&key), RECV),
    )
    .await;
    let deadline = Instant::now() + Duration::from_secs(60);

    let mut first = signed_monitor(vehicle.local_addr().unwrap(), &dir);
    let monitor_addr = from_monitor(&vehicle, deadline, |_| true);
    let mut captured = Vec::new();
    // Heartbeats until the monitor connected and saved the vehicle's stream.
    while !(text(&log).contains("\"event\":\"connected\"")
        && text(&state).contains("\"system_id\":1,\"component_id\":1"))
    {
        assert!(
            Instant::now() < deadline,
            "no connect / save: {}",
            text(&state)
        );
        let frame = signer.send(&heartbeat()).await.unwrap().frame;
        vehicle.send_to(&frame, monitor_addr).unwrap();
        captured.push(frame);
        from_monitor(&vehicle, deadline, |_| true);
    }
    first.kill().unwrap();
    first.wait().unwrap();
    let before = text(&log).len();

    let mut second = signed_monitor(vehicle.local_addr().unwrap(), &dir);
    let new_addr = from_monitor(&vehicle, deadline, |from| from != monitor_addr);
    for frame in &captured {
        vehicle.send_to(frame, new_addr).unwrap();
    }
    // Two of its 1 Hz heartbeats later the replays were handled (one loop, in order).
    for _ in 0..2 {
        from_monitor(&vehicle, deadline, |_| true);
    }
    let session = text(&log)[before..].to_owned();
    assert!(session.starts_with("{\"event\":\"started\""), "{session}");
    assert!(
        !session.contains("\"event\":\"connected\""),
        "a captured frame was accepted after the restart: {session}"
    );
    // Fresh frames are accepted (once past the crash margin).
    while !text(&log)[before..].contains("\"event\":\"connected\"") {
        assert!(Instant::now() < deadline, "fresh frames never accepted");
        let frame = signer.send(&heartbeat()).await.unwrap().frame;
        vehicle.send_to(&frame, new_addr).unwrap();
        from_monitor(&vehicle, deadline, |_| true);
    }
    let _ = std::process::Command::new("kill")
        .args(["-TERM", &second.id().to_string()])
        .status();
    while second.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "no stop on SIGTERM");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        text(&state).contains("\"clean_shutdown\":true"),
        "{}",
        text(&state)
    );
}

/// A key mismatch is not silent: a signing `udpin` link counts what it drops by
/// reason (unsigned, bad signature), and says nothing is counted on a stream link,
/// where the mavlink crate drops such frames without telling.
#[tokio::test]
async fn frames_dropped_by_signing_are_counted_by_reason() {
    let ours = SigningKey::from_secret([5; 32]);
    let theirs = SigningKey::from_secret([6; 32]);
    let (monitor, addr) = udpin(link_options(Identity::companion(1), Some(&ours), RECV)).await;
    let unsigned = udpout(addr, link_options(Identity::autopilot(1), None, RECV)).await;
    let other_key = udpout(
        addr,
        link_options(Identity::autopilot(1), Some(&theirs), RECV),
    )
    .await;
    for _ in 0..3 {
        unsigned.send(&heartbeat()).await.unwrap();
    }
    for _ in 0..2 {
        other_key.send(&heartbeat()).await.unwrap();
    }
    assert_eq!(received(&monitor).await, 0);
    let d = monitor
        .signing_drops()
        .expect("a keyed UDP link counts its drops");
    assert_eq!(
        (d.unsigned, d.bad_signature, d.replayed),
        (3, 2, 0),
        "{d:?}"
    );
    // Without a key nothing is dropped for signing, and nothing is counted.
    let (plain, addr) = udpin(link_options(Identity::companion(1), None, RECV)).await;
    udpout(addr, link_options(Identity::autopilot(1), None, RECV))
        .await
        .send(&heartbeat())
        .await
        .unwrap();
    assert_eq!(received(&plain).await, 1);
    assert_eq!(plain.signing_drops(), None);
}
