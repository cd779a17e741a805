//! `driftguard monitor --check` against the bundled SITL and against peers that
//! do not answer: a correctly configured vehicle is ready (exit 0), each parameter
//! set wrong is named in one line (exit 1), an autopilot that does not answer
//! PARAM_REQUEST_READ is "unknown" (exit 1), and no autopilot at all is one line
//! naming the address (exit 1).
//!
//! The running monitor (no `--check`) reads the same parameters at connect: one
//! `readiness` line in its decision log, a warning per problem on the console.
//!
//! Loopback UDP on ephemeral ports; every run is bounded.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{Out, driftguard, free_port, output_within};

use std::net::UdpSocket;
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use driftguard::link::peer::SyntheticAutopilot;
use driftguard::link::transport::{Link, LinkOptions};
use driftguard::link::vocab::Identity;
use driftguard::link::{MavMessage, dialect};
use driftguard_sitl::autopilot::{LinkSpec, ServeConfig, serve};
use driftguard_sitl::scenario::Scenario;
use driftguard_sitl::world::World;

/// Bound on one `--check` run (10 s for the HEARTBEAT at most, 3 s for the
/// parameters, and the start-up of a debug binary on a loaded machine).
const RUN_LIMIT: Duration = Duration::from_secs(60);

const POLICY: &str = "extnav,ekf-source,mode:land";

/// The bundled SITL on its own thread (real time, `udpin` on an ephemeral port),
/// with `params` set at start as `serve --param` sets them; returns its port.
fn start_sitl(params: &[(&str, f32)]) -> u16 {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = socket.local_addr().unwrap().port();
    let world = World::new(&Scenario::paper().unwrap(), None, 2).unwrap();
    let mut cfg = ServeConfig::new(
        world,
        LinkSpec::Udp {
            socket,
            inbound: true,
        },
    );
    cfg.params = params.iter().map(|(n, v)| ((*n).to_owned(), *v)).collect();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let _ = rt.block_on(serve(cfg, std::future::pending()));
    });
    port
}

/// An autopilot that only beats: HEARTBEATs (ArduCopter, system 1) every 200 ms
/// once it has heard a peer, and never a PARAM_VALUE. Returns its port.
fn start_mute_autopilot() -> u16 {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = socket.local_addr().unwrap().port();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            let options = LinkOptions {
                recv_timeout: Duration::from_millis(200),
                ..LinkOptions::new(Identity::autopilot(1))
            };
            let link = Link::from_udp_socket(socket, true, options).await.unwrap();
            let (header, beat) = SyntheticAutopilot { system_id: 1 }.heartbeat(4);
            loop {
                // Whatever arrives (the check's HEARTBEAT, its PARAM_REQUEST_READs)
                // goes unanswered; the receive only teaches the link its peer.
                let _ = link.recv().await;
                let _ = link.send_as(header, &beat).await;
            }
        });
    });
    port
}

fn check(port: u16) -> Out {
    output_within(
        driftguard()
            .env("NO_COLOR", "1")
            .args(["monitor", "--check", "--response", POLICY, "--connect"])
            .arg(format!("udpout:127.0.0.1:{port}")),
        RUN_LIMIT,
    )
}

#[test]
fn a_correctly_configured_sitl_is_ready() {
    let out = check(start_sitl(&[]));
    assert!(out.ok, "{}\n{}", out.stdout, out.stderr);
    assert_eq!(
        out.stdout.lines().collect::<Vec<_>>(),
        [
            "extnav ready",
            "ekf-source ready",
            "mode:LAND ready",
            "fallback ready: extnav, ekf-source, mode:LAND",
        ],
        "{}",
        out.stderr
    );
}

#[test]
fn ek3_src2_posxy_none_is_named_and_fails() {
    let out = check(start_sitl(&[("EK3_SRC2_POSXY", 0.0)]));
    assert!(!out.ok, "{}", out.stdout);
    let lines: Vec<&str> = out.stdout.lines().collect();
    assert!(
        lines.contains(&"extnav not ready: EK3_SRC2_POSXY = 0 (None), needs 6 (ExternalNav)"),
        "{}",
        out.stdout
    );
    // Set 2 still has ExternalNav velocity: ekf-source can work.
    assert!(lines.contains(&"ekf-source ready"), "{}", out.stdout);
    assert_eq!(
        lines.iter().filter(|l| l.starts_with("extnav not ready:") || l.starts_with("ekf-source not ready:")).count(),
        1,
        "{}",
        out.stdout
    );
    assert!(
        out.stderr
            .contains("driftguard: error: the response extnav,ekf-source,mode:LAND is not ready"),
        "{}",
        out.stderr
    );
}

#[test]
fn viso_type_none_is_named_and_fails() {
    let out = check(start_sitl(&[("VISO_TYPE", 0.0)]));
    assert!(!out.ok, "{}", out.stdout);
    let lines: Vec<&str> = out.stdout.lines().collect();
    assert!(
        lines.contains(&"extnav not ready: VISO_TYPE = 0 (None), needs 1 (MAVLink)"),
        "{}",
        out.stdout
    );
    assert!(
        lines.contains(&"fallback not ready: extnav; ready: ekf-source, mode:LAND"),
        "{}",
        out.stdout
    );
}

#[test]
fn several_wrong_parameters_are_each_named() {
    let out = check(start_sitl(&[
        ("EK3_SRC2_VELXY", 3.0),
        ("EK3_SRC_OPTIONS", 1.0),
        ("AHRS_EKF_TYPE", 2.0),
    ]));
    assert!(!out.ok, "{}", out.stdout);
    for want in [
        "extnav not ready: EK3_SRC2_VELXY = 3 (GPS), needs 6 (ExternalNav) or 0 (None)",
        "extnav not ready: EK3_SRC_OPTIONS = 1 (FuseAllVelocities set), needs bit 0 (FuseAllVelocities) clear",
        "extnav not ready: AHRS_EKF_TYPE = 2 (EKF2), needs 3 (EKF3)",
        "ekf-source not ready: EK3_SRC2_VELXY = 3 (GPS), needs 0 (None), 5 (OpticalFlow), 6 (ExternalNav) or 7 (WheelEncoder)",
    ] {
        assert!(
            out.stdout.lines().any(|l| l == want),
            "{want}\n{}",
            out.stdout
        );
    }
}

/// PARAM_SET `name` = `value` to the SITL on `port` as a ground station would
/// (255/190), until its PARAM_VALUE echo carries the value (bounded).
fn param_set(port: u16, name: &str, value: f32) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let gcs = Identity {
            system_id: 255,
            component_id: 190,
        };
        let options = LinkOptions {
            recv_timeout: Duration::from_millis(200),
            ..LinkOptions::new(gcs)
        };
        let link = Link::connect(&format!("udpout:127.0.0.1:{port}"), options)
            .await
            .unwrap();
        let set = MavMessage::PARAM_SET(dialect::PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            param_type: dialect::MavParamType::MAV_PARAM_TYPE_INT8,
        });
        let start = Instant::now();
        loop {
            assert!(start.elapsed() < RUN_LIMIT, "no PARAM_VALUE echo of {name}");
            link.send(&set).await.unwrap();
            if let Ok(r) = link.recv().await
                && let MavMessage::PARAM_VALUE(p) = &r.message
                && p.param_id.to_str().unwrap_or("") == name
                && p.param_value == value
            {
                return;
            }
        }
    });
}

#[test]
fn a_parameter_set_wrong_by_param_set_while_the_sitl_runs_is_named() {
    let port = start_sitl(&[]);
    assert!(check(port).ok, "a fresh SITL is ready");
    param_set(port, "EK3_SRC2_VELZ", 3.0);
    let out = check(port);
    assert!(!out.ok, "{}", out.stdout);
    assert!(
        out.stdout
            .lines()
            .any(|l| l
                == "extnav not ready: EK3_SRC2_VELZ = 3 (GPS), needs 6 (ExternalNav) or 0 (None)"),
        "{}",
        out.stdout
    );
}

#[test]
fn an_autopilot_that_does_not_answer_is_unknown_not_ready() {
    let out = check(start_mute_autopilot());
    assert!(!out.ok, "{}", out.stdout);
    let lines: Vec<&str> = out.stdout.lines().collect();
    assert!(
        lines.contains(&"extnav unknown: EK3_SRC2_POSXY not answered in 3 s"),
        "{}",
        out.stdout
    );
    assert!(
        !lines.iter().any(|l| l.starts_with("extnav ready")),
        "{}",
        out.stdout
    );
    assert!(
        lines.contains(&"fallback unknown: extnav, ekf-source; ready: mode:LAND"),
        "{}",
        out.stdout
    );
}

#[test]
fn no_autopilot_is_one_line_naming_the_address() {
    let port = free_port();
    let out = check(port);
    assert!(!out.ok, "{}", out.stdout);
    assert_eq!(out.stdout, "", "{}", out.stdout);
    let want = format!("driftguard: error: no HEARTBEAT on udpout:127.0.0.1:{port} in 10 s");
    assert!(
        out.stderr.lines().any(|l| l == want),
        "{want}\n{}",
        out.stderr
    );
}

fn read(p: &Path) -> String {
    String::from_utf8_lossy(&std::fs::read(p).unwrap_or_default()).into_owned()
}

/// The running monitor against `port` with a decision log in `dir`, until its
/// `readiness` line is written (bounded); then SIGTERM. Returns (that line, stderr).
fn monitor_until_readiness(dir: &Path, port: u16) -> (String, String) {
    let log = dir.join("decisions.jsonl");
    let mut child: Child = driftguard()
        .env("NO_COLOR", "1")
        .args([
            "monitor",
            "--no-state-file",
            "--response",
            POLICY,
            "--connect",
        ])
        .arg(format!("udpout:127.0.0.1:{port}"))
        .arg("--decision-log")
        .arg(&log)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(dir.join("stdout")).unwrap())
        .stderr(std::fs::File::create(dir.join("stderr")).unwrap())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let line = loop {
        if let Some(l) = read(&log)
            .lines()
            .find(|l| l.contains(r#""event":"readiness""#))
        {
            break l.to_owned();
        }
        if let Some(status) = child.try_wait().unwrap() {
            panic!("monitor exited ({status}): {}", read(&dir.join("stderr")));
        }
        if start.elapsed() > RUN_LIMIT {
            let _ = child.kill();
            panic!("no readiness line: {}", read(&dir.join("stderr")));
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let _ = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(15) {
            let _ = child.kill();
            panic!("monitor did not stop on SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    (line, read(&dir.join("stderr")))
}

#[test]
fn the_running_monitor_logs_readiness_at_connect() {
    let dir = common::TempDir::new("readiness-live-good");
    let (line, stderr) = monitor_until_readiness(&dir, start_sitl(&[]));
    assert!(line.contains(r#""ready":true"#), "{line}");
    assert!(
        line.contains(r#""summary":"fallback ready: extnav, ekf-source, mode:LAND""#),
        "{line}"
    );
    assert!(!stderr.contains(" WARN "), "{stderr}");
}

#[test]
fn the_running_monitor_warns_of_each_wrong_parameter_once() {
    let dir = common::TempDir::new("readiness-live-wrong");
    let (line, stderr) = monitor_until_readiness(&dir, start_sitl(&[("VISO_TYPE", 0.0)]));
    assert!(line.contains(r#""ready":false"#), "{line}");
    let want = "extnav not ready: VISO_TYPE = 0 (None), needs 1 (MAVLink)";
    assert!(line.contains(want), "{line}");
    let warned: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains(" WARN ") && l.contains(want))
        .collect();
    assert_eq!(warned.len(), 1, "{stderr}");
}
