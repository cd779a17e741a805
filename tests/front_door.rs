//! The front door: what a new user sees on the quick start and on the first mistakes.
//!
//! - Quiet by default: a monitor waiting for its autopilot prints no warning and one
//!   "waiting for the autopilot's HEARTBEAT on ADDR (N s)" line (udpin and udpout),
//!   never "send failed … no peer heard yet"; a monitor flying a nominal SITL mission
//!   prints no warning at all (the IMU arriving after the first fix is routine); its
//!   shutdown line is its own (`driftguard::…`), not the simulator's; `--bench` says a
//!   refused stream request once, not thousands of times.
//! - Diagnostics: a bad `[detector] primary` lists every choice, the default first; a
//!   TOML error is one line with its line and column in words.
//! - `detect --detector bocpd-dq` is the monitor's own `bocpd_dq`: the same MAP run
//!   length as the rehearsal's decision log, tick by tick, and an alarm when q turns
//!   down.
//!
//! Loopback UDP on ephemeral ports; every wait is a readiness wait with a deadline.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{TempDir, driftguard, free_port, output, output_with_stdin};

use std::net::UdpSocket;
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use driftguard_sitl::autopilot::{Clock, LinkSpec, ServeConfig, TickMessage, serve};
use driftguard_sitl::scenario::Scenario;
use driftguard_sitl::world::World;

const DEADLINE: Duration = Duration::from_secs(60);
const POLL: Duration = Duration::from_millis(20);

fn read(p: &Path) -> String {
    String::from_utf8_lossy(&std::fs::read(p).unwrap_or_default()).into_owned()
}

/// `driftguard monitor ARGS`, stderr to `dir/stderr`, stdout to `dir/stdout`, state
/// under `dir` (never the real home).
fn spawn_monitor(dir: &Path, args: &[&str]) -> Child {
    driftguard()
        .env("XDG_STATE_HOME", dir.join("xdg"))
        .env("NO_COLOR", "1")
        .arg("monitor")
        .args(args)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(dir.join("stdout")).unwrap())
        .stderr(std::fs::File::create(dir.join("stderr")).unwrap())
        .spawn()
        .unwrap()
}

fn wait_for(what: &str, child: &mut Child, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("monitor exited ({status}) while waiting for {what}");
        }
        assert!(start.elapsed() < DEADLINE, "timed out waiting for {what}");
        std::thread::sleep(POLL);
    }
}

/// SIGTERM, as systemd stops it, and wait (bounded) for the end.
fn stop(child: &mut Child) {
    let _ = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(15) {
            let _ = child.kill();
            panic!("monitor did not stop on SIGTERM");
        }
        std::thread::sleep(POLL);
    }
}

fn warnings(stderr: &str) -> Vec<&str> {
    stderr.lines().filter(|l| l.contains(" WARN ")).collect()
}

/// A monitor whose autopilot is not there yet: one info line naming the address and
/// the time waited, no warning, no "send failed".
fn waits_quietly(connect: &str, want: &str) {
    let dir = TempDir::new("front-door-wait");
    let mut m = spawn_monitor(&dir, &["--connect", connect]);
    wait_for("the waiting line", &mut m, || {
        read(&dir.join("stderr")).contains("waiting for the autopilot")
    });
    stop(&mut m);
    let stderr = read(&dir.join("stderr"));
    assert_eq!(warnings(&stderr), Vec::<&str>::new(), "{stderr}");
    let waiting: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("waiting for the autopilot"))
        .collect();
    assert_eq!(waiting.len(), 1, "{stderr}");
    assert!(
        waiting[0].contains(" INFO ")
            && waiting[0].contains(&format!(
                "waiting for the autopilot's HEARTBEAT on {connect} (5 s): {want}"
            )),
        "{}",
        waiting[0]
    );
    assert!(!stderr.contains("send failed"), "{stderr}");
    assert!(!stderr.contains("driftguard_sitl"), "{stderr}");
    assert!(
        stderr
            .lines()
            .any(|l| l.contains("driftguard::cli::monitor: shutdown requested")),
        "{stderr}"
    );
    let stdout = read(&dir.join("stdout"));
    assert!(stdout.contains(" 0 send failures"), "{stdout}");
}

#[test]
fn a_monitor_waiting_on_udpin_says_so_once_and_warns_of_nothing() {
    let port = free_port();
    waits_quietly(
        &format!("udpin:127.0.0.1:{port}"),
        "nothing heard: is the autopilot sending to this address?",
    );
}

#[test]
fn a_monitor_sending_to_nobody_on_udpout_says_so_once() {
    let port = free_port();
    waits_quietly(
        &format!("udpout:127.0.0.1:{port}"),
        "sending our HEARTBEAT there, nothing heard back",
    );
}

/// The bundled SITL, nominal, lockstep on the monitor's tick message, on its own
/// thread until the test process ends; returns its port.
fn start_sitl() -> u16 {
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
    cfg.clock = Clock::Lockstep {
        timeout: Duration::from_millis(200),
        tick: TickMessage::parse("NAMED_VALUE_FLOAT:tick").unwrap(),
    };
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let _ = rt.block_on(serve(cfg, std::future::pending()));
    });
    port
}

#[test]
fn a_nominal_flight_prints_no_warning() {
    let dir = TempDir::new("front-door-nominal");
    let port = start_sitl();
    let log = dir.join("decisions.jsonl");
    let mut m = spawn_monitor(
        &dir,
        &[
            "--connect",
            &format!("udpout:127.0.0.1:{port}"),
            "--mode",
            "fly",
            "--decision-log",
            log.to_str().unwrap(),
            "--decision-log-level",
            "tick",
        ],
    );
    // Well past the IMU's arrival and the ins check's warm-up.
    wait_for("150 ticks", &mut m, || {
        read(&log).matches("\"tick\":").count() >= 150
    });
    stop(&mut m);
    let stderr = read(&dir.join("stderr"));
    assert!(stderr.contains("autopilot connected"), "{stderr}");
    assert!(stderr.contains("ins check available"), "{stderr}");
    assert_eq!(warnings(&stderr), Vec::<&str>::new(), "{stderr}");
    assert!(
        !stderr.contains("alarm"),
        "a nominal flight alarmed: {stderr}"
    );
}

#[test]
fn bench_says_each_refused_stream_request_once() {
    let out = output(
        driftguard()
            .env("NO_COLOR", "1")
            .args(["monitor", "--bench", "3000"]),
    );
    assert!(out.ok, "{}", out.stderr);
    let refused = out
        .stderr
        .lines()
        .filter(|l| l.contains("stream request not accepted"))
        .count();
    // The synthetic autopilot answers nothing: each of the requests times out again
    // and again; each is said once (the decision log keeps every outcome).
    assert!(
        (1..=20).contains(&refused),
        "{refused} lines:\n{}",
        out.stderr
    );
    // One warning per decision-log level at most: the synthetic fixes come without
    // an IMU, which a real vehicle must stream.
    let warned = warnings(&out.stderr);
    assert!(
        warned.len() <= 2
            && warned
                .iter()
                .all(|l| l.contains("ins check still unavailable")),
        "{}",
        out.stderr
    );
}

#[test]
fn config_mistakes_are_one_readable_line() {
    let dir = TempDir::new("front-door-config");
    let refused = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        let out = output(driftguard().arg("monitor").arg("--config").arg(&p));
        assert!(!out.ok);
        let lines: Vec<&str> = out.stderr.lines().collect();
        assert_eq!(lines.len(), 1, "{}", out.stderr);
        lines[0].to_owned()
    };
    let line = refused("ins.toml", "[detector]\nprimary = \"ins\"\n");
    assert!(
        line.contains("bocpd_dq|ins, bocpd_dq, bocpd, page_hinkley, threshold, lstm_ae"),
        "{line}"
    );
    let line = refused("type.toml", "[streams]\ngps_raw_int_hz = \"fast\"\n");
    assert!(
        line.contains("line 2, column 18 (gps_raw_int_hz = \"fast\"): invalid type"),
        "{line}"
    );
    assert!(!line.contains(" | "), "{line}");
}

#[test]
fn no_state_file_and_state_file_do_not_go_together() {
    let out = output(driftguard().args([
        "monitor",
        "--no-state-file",
        "--state-file",
        "/tmp/x.json",
        "--clear-alarm",
    ]));
    assert!(!out.ok);
    assert!(out.stderr.contains("cannot be used with"), "{}", out.stderr);
}

/// `(tick, map_run_length)` of `bocpd_dq` in a tick-level decision log.
fn monitor_map_run_lengths(log: &str) -> Vec<(u64, u64)> {
    log.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| {
            let tick = v.get("tick")?.as_u64()?;
            let d = v
                .get("detectors")?
                .as_array()?
                .iter()
                .find(|d| d.get("name").and_then(|n| n.as_str()) == Some("bocpd_dq"))?;
            Some((tick, d.get("map_run_length")?.as_u64()?))
        })
        .collect()
}

/// `detect`'s rows as `(t, x, map_run_length, alarm)` (`map` empty on the first row).
fn detect_rows(stdout: &str) -> Vec<(u64, f64, Option<u64>, bool)> {
    let mut lines = stdout.lines();
    assert_eq!(lines.next(), Some("t,x,dq,map_run_length,alarm"));
    lines
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (
                c[0].parse().unwrap(),
                c[1].parse().unwrap(),
                c[3].parse().ok(),
                c[4] == "1",
            )
        })
        .collect()
}

#[test]
fn detect_bocpd_dq_is_the_monitors_detector_and_alarms_when_q_turns_down() {
    let dir = TempDir::new("front-door-detect");
    let out = output(
        driftguard()
            .args(["rehearse", "--attacked-only", "--response", "ekf-source"])
            .arg("--decision-log-dir")
            .arg(dir.path()),
    );
    assert!(out.ok, "{}", out.stderr);
    let log = read(&dir.join("episode-1-drift.jsonl"));
    let monitor = monitor_map_run_lengths(&log);
    assert!(monitor.len() > 100);
    // The series of this rehearsal (as fixtures/series/README.md extracts it).
    let mut csv = "tick,q\n".to_owned();
    for l in log.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        if let (Some(t), Some(q)) = (v.get("tick"), v.get("q").and_then(|q| q.as_f64())) {
            csv.push_str(&format!("{t},{q:?}\n"));
        }
    }
    let out = output_with_stdin(
        driftguard().args(["detect", "--column", "q", "--detector", "bocpd_dq"]),
        &csv,
    );
    let rows = detect_rows(out.success());
    // Row k + 1 is tick k; neither has a run length on the first (no Δq yet).
    let theirs: Vec<(u64, u64)> = rows
        .iter()
        .filter_map(|(t, _, map, _)| Some((t - 1, (*map)?)))
        .collect();
    assert_eq!(theirs.len(), rows.len() - 1);
    assert_eq!(theirs, monitor);
    // The paper's picture of an attack on q: from tick 100 q turns down and stays
    // low. The same series with q falling 0.5 per tick from there (Δq shifted by
    // ≈ 2.4 σ0 of the nominal Δq) alarms within a few ticks of the turn.
    let turned: String = std::iter::once("q".to_owned())
        .chain(rows.iter().map(|(t, x, _, _)| {
            let k = (*t as f64 - 101.0).max(0.0);
            format!("{:?}", x - 0.5 * k)
        }))
        .collect::<Vec<_>>()
        .join("\n");
    let out = output_with_stdin(
        driftguard().args(["detect", "--column", "q", "--detector", "bocpd-dq"]),
        &turned,
    );
    let first = detect_rows(out.success())
        .into_iter()
        .find(|r| r.3)
        .map(|r| r.0);
    assert!(
        first.is_some_and(|t| (101..=115).contains(&t)),
        "first alarm at row {first:?}"
    );
}
