//! `driftguard-sitl serve` as a process: exit on the outcome with the JSON
//! summary on stdout; bad flags give one error line. Bounded waits.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{Out, output_within, sitl};

use std::net::UdpSocket;
use std::time::Duration;

/// `driftguard-sitl ARGS`, killed (and the test failed) after 60 s.
fn run_bounded(args: &[&str]) -> Out {
    output_within(sitl().args(args), Duration::from_secs(60))
}

#[test]
fn exits_on_the_outcome_with_a_json_summary() {
    // A listener we hold, so the SITL's datagrams have somewhere to go.
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = format!("udpout:{}", sock.local_addr().unwrap());
    // Nobody flies it: GUIDED hover until the step limit (500 ticks of 0.2 s
    // at 200x real time: half a second), which is a hover's planned end.
    let out = run_bounded(&[
        "serve",
        "--connect",
        &addr,
        "--speedup",
        "200",
        "--exit-on-outcome",
        "--seed",
        "3",
    ]);
    let line = out.success().lines().last().unwrap();
    assert!(
        line.starts_with("{\"outcome\":\"hover-end\",\"steps\":500,\"t_s\":100.0,"),
        "{line}"
    );
    assert!(line.ends_with('}'));
    assert!(
        line.contains("\"source\":\"gnss\",\"mode\":\"GUIDED\""),
        "{line}"
    );
    // It spoke: at least the first HEARTBEAT reached us.
    sock.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut buf = [0u8; 512];
    let n = sock.recv(&mut buf).unwrap();
    assert_eq!(buf[0], 0xFD, "MAVLink 2");
    assert!(n > 12);
}

#[test]
fn bad_flags_are_one_line_errors() {
    for (args, needle) in [
        (vec!["serve", "--connect", "bogus:1"], "--connect"),
        (
            vec!["serve", "--lockstep", "--tick-message", "NOPE"],
            "--tick-message",
        ),
        (vec!["serve", "--speedup=0"], "--speedup"),
        (vec!["serve", "--attack", "nope"], "--attack"),
        (
            vec!["serve", "--signing-key", "/nonexistent/key"],
            "--signing-key",
        ),
    ] {
        let out = run_bounded(&args);
        assert!(!out.ok, "{args:?}");
        let err = out.stderr;
        let last = err.lines().last().unwrap();
        assert!(last.starts_with("driftguard-sitl: error: "), "{last}");
        assert!(last.contains(needle), "{args:?}: {last}");
    }
}

#[test]
#[cfg(unix)]
fn sigterm_stops_serve_with_its_summary() {
    // systemd and a shell's `kill` stop a server with SIGTERM: the summary line must
    // still come out (issue 11, defect 9).
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = format!("udpout:{}", sock.local_addr().unwrap());
    let mut child = sitl()
        .args(["serve", "--connect", &addr, "--seed", "3"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Serving: its first heartbeat reached us.
    sock.set_read_timeout(Some(Duration::from_secs(20)))
        .unwrap();
    let mut buf = [0u8; 512];
    sock.recv(&mut buf).unwrap();
    let status = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let start = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            panic!("serve did not stop on SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{:?}", out.status);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().unwrap_or_default();
    assert!(line.starts_with("{\"outcome\":null,\"steps\":"), "{stdout}");
}
