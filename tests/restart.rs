//! Issue 11, defect 6: a restart (systemd `Restart=on-failure`, the same paths) loses
//! nothing and forgets no alarm. The real `driftguard monitor` binary flies the
//! bundled SITL autopilot (in this process, lockstep, the paper's drift) over
//! loopback UDP on an ephemeral port; it is killed with SIGKILL after its alarm,
//! restarted with the same decision log, tlog and state file, and must:
//! - keep every byte written before (the old files are byte prefixes of the new);
//! - say `restored_alarm` in its decision log and report GNSS_INTEGRITY DETECTED
//!   (read from what it sent, in its own `--record` tlog), without latching again;
//! - let `--clear-alarm` clear it, printing what it cleared.
//!
//! Every wait has a deadline; the polls are readiness waits on files, no fixed sleeps.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{TempDir, driftguard, output};

use std::net::UdpSocket;
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use driftguard::link::MavMessage;
use driftguard::link::dialect;
use driftguard::link::tlog::TlogReader;
use driftguard_sitl::autopilot::{Clock, LinkSpec, ServeConfig, TickMessage, serve};
use driftguard_sitl::gnss::AttackKind;
use driftguard_sitl::scenario::Scenario;
use driftguard_sitl::world::World;

const DEADLINE: Duration = Duration::from_secs(90);
const POLL: Duration = Duration::from_millis(20);

/// The SITL on its own thread, serving until the test process ends.
fn start_sitl() -> u16 {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = socket.local_addr().unwrap().port();
    let scenario = Scenario::paper().unwrap();
    let world = World::new(&scenario, Some(AttackKind::Drift), 3).unwrap();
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

fn monitor(port: u16, dir: &Path) -> Child {
    monitor_with(port, dir, Some(&dir.join("state.json")))
}

/// The monitor of these tests; `state` = `--state-file`, or none (the default path,
/// under `XDG_STATE_HOME` = `dir/xdg`).
fn monitor_with(port: u16, dir: &Path, state: Option<&Path>) -> Child {
    let mut c = driftguard();
    c.env("XDG_STATE_HOME", dir.join("xdg"))
        .args(["monitor", "--connect"])
        .arg(format!("udpout:127.0.0.1:{port}"))
        .args([
            "--target-system",
            "1",
            "--mode",
            "fly",
            "--response",
            "ekf-source",
        ])
        .arg("--decision-log")
        .arg(dir.join("decisions.jsonl"))
        .arg("--record")
        .arg(dir.join("flight.tlog"));
    if let Some(state) = state {
        c.arg("--state-file").arg(state);
    }
    c.stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Poll `cond` until it holds (readiness), failing after [`DEADLINE`].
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

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_default()
}

fn text(p: &Path) -> String {
    String::from_utf8_lossy(&read(p)).into_owned()
}

/// GNSS_INTEGRITY spoofing states sent by the monitor (component 191) in `bytes`.
fn integrity_sent(bytes: &[u8]) -> Vec<dialect::GpsSpoofingState> {
    TlogReader::new(bytes)
        .filter_map(Result::ok)
        .filter(|e| e.header.component_id == 191)
        .filter_map(|e| match e.message {
            MavMessage::GNSS_INTEGRITY(g) => Some(g.spoofing_state),
            _ => None,
        })
        .collect()
}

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

#[test]
fn kill_9_after_the_alarm_then_restart_keeps_every_byte_and_the_alarm_until_cleared() {
    let dir = TempDir::new("restart-kill9");
    let (log, tlog, state) = (
        dir.join("decisions.jsonl"),
        dir.join("flight.tlog"),
        dir.join("state.json"),
    );
    let port = start_sitl();

    let mut first = monitor(port, dir.path());
    wait_for("the alarm", &mut first, || {
        text(&log).contains("\"first_alarm\":true")
    });
    // The alarm is persisted before its decision line is written.
    assert!(
        text(&state).contains("\"first_alarm_us\""),
        "{}",
        text(&state)
    );
    // Mid-flight, a few more records after the alarm, then SIGKILL.
    let at_alarm = read(&tlog).len();
    wait_for("records after the alarm", &mut first, || {
        read(&tlog).len() > at_alarm + 2_000
    });
    first.kill().unwrap();
    first.wait().unwrap();
    let (old_log, old_tlog) = (read(&log), read(&tlog));
    assert!(!old_log.is_empty() && old_tlog.len() > 2_000);

    let mut second = monitor(port, dir.path());
    wait_for("restored_alarm in the decision log", &mut second, || {
        text(&log).contains("\"event\":\"restored_alarm\"")
    });
    wait_for(
        "GNSS_INTEGRITY DETECTED from the restarted monitor",
        &mut second,
        || {
            let now = read(&tlog);
            now.len() > old_tlog.len()
                && integrity_sent(&now[old_tlog.len()..])
                    .contains(&dialect::GpsSpoofingState::GPS_SPOOFING_STATE_DETECTED)
        },
    );
    // Keep flying the attacked stream a while: no second latch, never NOT_SPOOFED.
    let ticks_before = text(&log).len();
    wait_for("ticks of the restarted monitor", &mut second, || {
        read(&tlog).len() > old_tlog.len() + 20_000
    });
    stop(&mut second);
    assert!(text(&log).len() >= ticks_before);

    let (new_log, new_tlog) = (read(&log), read(&tlog));
    assert!(
        new_log.starts_with(&old_log),
        "the decision log lost or changed lines written before the restart"
    );
    assert!(
        new_tlog.starts_with(&old_tlog),
        "the tlog lost or changed records written before the restart"
    );
    let restarted = String::from_utf8_lossy(&new_log[old_log.len()..]).into_owned();
    let mut lines = restarted.lines();
    assert!(
        lines.next().unwrap().starts_with("{\"event\":\"started\""),
        "{restarted}"
    );
    assert!(
        lines
            .next()
            .unwrap()
            .starts_with("{\"event\":\"restored_alarm\""),
        "{restarted}"
    );
    assert!(
        !restarted.contains("\"first_alarm\":true"),
        "the restarted monitor latched again: {restarted}"
    );
    for line in String::from_utf8_lossy(&new_log).lines() {
        serde_json::from_str::<serde_json::Value>(line)
            .unwrap_or_else(|e| panic!("not one JSON object per line ({e}): {line}"));
    }
    let sent = integrity_sent(&new_tlog[old_tlog.len()..]);
    assert!(
        !sent.contains(&dialect::GpsSpoofingState::GPS_SPOOFING_STATE_NOT_SPOOFED),
        "{sent:?}"
    );

    // The operator clears it; a second clear has nothing to clear.
    let out = output(
        driftguard()
            .args(["monitor", "--clear-alarm", "--state-file"])
            .arg(&state),
    );
    let said = out.success();
    assert!(
        said.contains("cleared from") && said.contains("alarm latched at vehicle time"),
        "{said}"
    );
    assert!(!text(&state).contains("\"alarm\""), "{}", text(&state));
    let again = output(
        driftguard()
            .args(["monitor", "--clear-alarm", "--state-file"])
            .arg(&state),
    );
    assert!(
        again.success().contains("nothing cleared"),
        "{}",
        again.stdout
    );
}

#[test]
fn kill_9_at_seeded_moments_loses_nothing_and_a_latched_alarm_survives_every_restart() {
    // Six SIGKILLs at moments drawn from a seed (after 300–6,000 more tlog bytes each:
    // before home, mid-flight, around the alarm), a restart after each on the same
    // files, then a clean stop. Every file written before a kill is a byte prefix of
    // the file after; every decision-log line is one JSON object; the alarm latches
    // once in the whole log, and every session started after it says restored_alarm.
    let dir = TempDir::new("restart-seeded");
    let (log, tlog) = (dir.join("decisions.jsonl"), dir.join("flight.tlog"));
    let port = start_sitl();
    let mut rng = driftguard_sitl::rng::seeded(11);
    let mut alarmed_before = false;
    for session in 0..7 {
        let (old_log, old_tlog) = (read(&log), read(&tlog));
        let mut child = monitor(port, dir.path());
        if session == 0 || !alarmed_before {
            wait_for("the session's started line", &mut child, || {
                read(&log).len() > old_log.len()
            });
        } else {
            wait_for("restored_alarm", &mut child, || {
                String::from_utf8_lossy(&read(&log)[old_log.len()..])
                    .contains("\"event\":\"restored_alarm\"")
            });
        }
        if session == 3 && !alarmed_before {
            // So that the later sessions have an alarm to restore.
            wait_for("the alarm", &mut child, || {
                String::from_utf8_lossy(&read(&log)[old_log.len()..])
                    .contains("\"first_alarm\":true")
            });
        }
        let grow = driftguard_sitl::rng::uniform_in(&mut rng, 300.0, 6_000.0) as usize;
        wait_for("more records", &mut child, || {
            read(&tlog).len() > old_tlog.len() + grow
        });
        if session < 6 {
            child.kill().unwrap();
        } else {
            stop(&mut child);
        }
        child.wait().unwrap();
        let (new_log, new_tlog) = (read(&log), read(&tlog));
        assert!(
            new_log.starts_with(&old_log),
            "session {session}: the log lost lines"
        );
        assert!(
            new_tlog.starts_with(&old_tlog),
            "session {session}: the tlog lost records"
        );
        let this = String::from_utf8_lossy(&new_log[old_log.len()..]).into_owned();
        if alarmed_before {
            assert!(
                this.lines()
                    .nth(1)
                    .is_some_and(|l| l.starts_with("{\"event\":\"restored_alarm\"")),
                "session {session} did not restore the alarm: {this}"
            );
            assert!(
                !this.contains("\"first_alarm\":true"),
                "latched again: {this}"
            );
        }
        alarmed_before |= this.contains("\"first_alarm\":true");
    }
    let all = text(&log);
    for line in all.lines() {
        serde_json::from_str::<serde_json::Value>(line)
            .unwrap_or_else(|e| panic!("not one JSON object per line ({e}): {line}"));
    }
    assert_eq!(all.matches("\"event\":\"started\"").count(), 7);
    assert_eq!(all.matches("\"first_alarm\":true").count(), 1);
}

/// The safe behaviour needs no flag: without `--state-file` the latched alarm is kept
/// at the default path (`$XDG_STATE_HOME/driftguard/state.json`) and restored by the
/// restarted monitor; `--clear-alarm` without a path clears it there.
#[test]
fn without_state_file_the_latched_alarm_survives_a_restart_at_the_default_path() {
    let dir = TempDir::new("restart-default-state");
    let log = dir.join("decisions.jsonl");
    let state = dir.join("xdg").join("driftguard").join("state.json");
    let port = start_sitl();

    let mut first = monitor_with(port, dir.path(), None);
    wait_for("the alarm", &mut first, || {
        text(&log).contains("\"first_alarm\":true")
    });
    assert!(
        text(&state).contains("\"first_alarm_us\""),
        "no alarm at the default path {}: {}",
        state.display(),
        text(&state)
    );
    first.kill().unwrap();
    first.wait().unwrap();
    let before = text(&log).len();

    let mut second = monitor_with(port, dir.path(), None);
    wait_for("restored_alarm in the decision log", &mut second, || {
        text(&log)[before..].contains("\"event\":\"restored_alarm\"")
    });
    stop(&mut second);
    assert!(
        !text(&log)[before..].contains("\"first_alarm\":true"),
        "the restarted monitor latched again"
    );

    let out = output(
        driftguard()
            .env("XDG_STATE_HOME", dir.join("xdg"))
            .args(["monitor", "--clear-alarm"]),
    );
    let said = out.success();
    assert!(
        said.contains(&format!("cleared from {}", state.display())),
        "{said}"
    );
    assert!(!text(&state).contains("\"alarm\""), "{}", text(&state));
}

#[test]
fn clear_alarm_marks_a_changed_px4_parameter_due_and_says_how_it_is_restored() {
    // The state a PX4 fallback leaves: the alarm, and EKF2_GPS_CTRL set 0 (was 7).
    let dir = TempDir::new("restart-px4-param");
    let state = dir.join("state.json");
    std::fs::write(
        &state,
        r#"{"version":1,"alarm":{"first_alarm_us":21000000,"response":"done","step":0,"policy":"ekf-source"},"params":[{"name":"EKF2_GPS_CTRL","original":7,"set_to":0,"param_type":6,"restore_due":false}]}"#,
    )
    .unwrap();
    let out = output(
        driftguard()
            .args(["monitor", "--clear-alarm", "--state-file"])
            .arg(&state),
    );
    let said = out.success();
    assert!(
        said.contains("EKF2_GPS_CTRL was set to 0 by the response (it was 7)")
            && said.contains("sets it back to 7 at its next connection"),
        "{said}"
    );
    let after = text(&state);
    assert!(!after.contains("\"alarm\""), "{after}");
    assert!(after.contains(r#""restore_due":true"#), "{after}");
}
