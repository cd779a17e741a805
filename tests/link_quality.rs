//! The hostile-link quality bar (docs/reliability.md, "The bar, through the relay"),
//! end to end: the bundled SITL and the monitor (`rehearse`, real `Link`s over loopback
//! UDP) with the seeded fault-injection relay (`tests/common/relay.rs`) between them.
//!
//! - **Loss**: 30 % of the datagrams dropped in each direction. Per seed, one nominal
//!   and one `drift` mission (lockstep; a lost fix or a lost answer costs the lockstep
//!   timeout, 200 ms here, so a mission takes about a minute of wall time). The drift must
//!   be alarmed and its fallback (SET_EKF_SOURCE_SET) acknowledged by the vehicle; the
//!   nominal mission must raise no alarm.
//! - **Cuts**: a nominal mission on the wall clock (`--realtime`) with cuts of 2–8 s (both
//!   directions dropped), their lengths drawn from the seed: no alarm, and for every cut
//!   one `link_lost` and one `link_recovered` in the decision log. The monitor's heartbeat
//!   timeout is 1.5 s here (config `[link] heartbeat_timeout_s`), below the shortest cut:
//!   with the default 3 s a cut shorter than 3 s is a gap in the fixes (no evidence, no
//!   tick across it) but not a link loss.
//!
//! CI runs a few seeds (`DRIFTGUARD_LINK_SEEDS`, default 2; `DRIFTGUARD_LINK_CUTS`,
//! default 3); `bash scripts/link-bar.sh` runs the bar itself (20 seeds, 10 cuts) and
//! prints the table. Each run prints one line per mission (`--nocapture` shows them).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::relay::Relay;
use common::{TempDir, decision_logs, free_port};

use std::path::Path;
use std::time::Duration;

use driftguard::cli::rehearse::{EpisodeResult, RehearseArgs, rehearse};

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The events named `event` in a decision log.
fn count_events(log: &str, event: &str) -> usize {
    let needle = format!("\"event\":\"{event}\"");
    log.lines().filter(|l| l.contains(&needle)).count()
}

/// The vehicle time of the first tick in a tick-level decision log, s (the start-up).
fn first_tick_s(log: &str) -> Option<f64> {
    log.lines()
        .find(|l| l.contains(r#""tick":0,"#))
        .and_then(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .and_then(|v| v["t_us"].as_u64())
        .map(|t| t as f64 * 1e-6)
}

fn read_log(dir: &Path, episode: u32, kind: &str) -> String {
    std::fs::read_to_string(dir.join(format!("episode-{episode}-{kind}.jsonl"))).unwrap()
}

/// One rehearsal (nominal then drift unless `attacked_only`) through `relay`.
fn through(relay: &Relay, port: u16, args: RehearseArgs) -> Vec<EpisodeResult> {
    rehearse(&RehearseArgs {
        sitl_connect: Some(format!("udpout:{}", relay.addr())),
        monitor_connect: Some(format!("udpin:127.0.0.1:{port}")),
        ..args
    })
    .unwrap()
}

fn acknowledged(r: &EpisodeResult) -> bool {
    r.response_outcome.as_deref() == Some("accepted")
}

#[test]
fn thirty_percent_loss_each_way_alarms_the_drift_acks_its_fallback_and_spares_nominal() {
    let seeds = env_u64("DRIFTGUARD_LINK_SEEDS", 2);
    let first = env_u64("DRIFTGUARD_LINK_FIRST_SEED", 1);
    let (mut drifts, mut alarmed, mut acked, mut nominal, mut false_alarms) = (0, 0, 0, 0, 0);
    for seed in first..first + seeds {
        let dir = TempDir::new("link-loss");
        let port = free_port();
        let monitor = format!("127.0.0.1:{port}").parse().unwrap();
        let relay = Relay::start(monitor, 1000 + seed)
            .drop(0.3, 0.3)
            .max_duration(Duration::from_secs(600))
            .run();
        let results = through(
            &relay,
            port,
            RehearseArgs {
                seed,
                attack: "drift".to_owned(),
                lockstep_timeout_ms: 200,
                decision_log_dir: Some(dir.path().to_path_buf()),
                ..RehearseArgs::default()
            },
        );
        let stats = relay.stop();
        let lost = |d: common::relay::DirStats| d.dropped as f64 / d.received.max(1) as f64;
        for r in &results {
            let log = read_log(
                dir.path(),
                r.episode,
                if r.attack == "none" {
                    "nominal"
                } else {
                    "drift"
                },
            );
            println!(
                "loss seed {seed}: {:<7} first tick {:>5} alarm {:>6} response {:<12} ticks {:>4} outcome {:<8} link lost {} (dropped {:.0} % / {:.0} %)",
                r.attack,
                first_tick_s(&log).map_or("-".to_owned(), |t| format!("{t:.1}s")),
                r.alarm_s.map_or("-".to_owned(), |a| format!("{a:.1}s")),
                r.response_outcome.as_deref().unwrap_or("-"),
                r.ticks,
                r.outcome,
                count_events(&log, "link_lost"),
                100.0 * lost(stats.a_to_b),
                100.0 * lost(stats.b_to_a),
            );
            let missed = if r.attack == "none" {
                r.alarm_s.is_some()
            } else {
                !acknowledged(r)
            };
            if missed {
                // Kept for a post-mortem (the temp dir goes with the test).
                let keep = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("link-quality");
                std::fs::create_dir_all(&keep).unwrap();
                let to = keep.join(format!("seed-{seed}-{}.jsonl", r.attack));
                std::fs::write(&to, &log).unwrap();
                println!("  kept its decision log: {}", to.display());
            }
            if r.attack == "none" {
                nominal += 1;
                false_alarms += usize::from(r.alarm_s.is_some());
            } else {
                drifts += 1;
                alarmed += usize::from(r.alarm_s.is_some());
                acked += usize::from(acknowledged(r));
            }
        }
        assert!(
            stats.a_to_b.dropped > 0 && stats.b_to_a.dropped > 0,
            "{stats:?}"
        );
    }
    println!(
        "loss 30 % each way, {seeds} seeds: drift alarmed {alarmed}/{drifts}, fallback acknowledged {acked}/{drifts}; nominal false alarms {false_alarms}/{nominal}"
    );
    assert_eq!(false_alarms, 0, "no false alarm under loss");
    // The bar is 95 %: over the few CI seeds that means every one.
    let bar = |k: usize| k as f64 >= 0.95 * drifts as f64;
    assert!(
        bar(alarmed) && bar(acked),
        "alarmed {alarmed}, acked {acked} of {drifts}"
    );
}

#[test]
fn cuts_of_two_to_eight_seconds_are_reported_each_time_and_raise_no_alarm() {
    let cuts = env_u64("DRIFTGUARD_LINK_CUTS", 3);
    let seed = env_u64("DRIFTGUARD_LINK_FIRST_SEED", 1);
    let dir = TempDir::new("link-cuts");
    let cfg = dir.path().join("monitor.toml");
    std::fs::write(&cfg, "[link]\nheartbeat_timeout_s = 1.5\n").unwrap();
    // Cut lengths from the seed (2–8 s), each after 6 s of clean link (the monitor
    // re-hears the 1 Hz heartbeat and ticks again); the first at 8 s into the flight.
    let mut rng = driftguard_sitl::rng::seeded(77 + seed);
    let mut schedule = Vec::new();
    let mut t = 8.0;
    for _ in 0..cuts {
        let len = driftguard_sitl::rng::uniform_in(&mut rng, 2.0, 8.0);
        schedule.push((t, t + len));
        t += len + 6.0;
    }
    let flight_s = t + 10.0;
    let mut done = Vec::new();
    let mut episode_seed = seed;
    // Fly nominal missions back to back until every cut has happened inside one: a
    // mission that ends before its cut is flown again with the rest of the schedule.
    while done.len() < schedule.len() {
        let port = free_port();
        let monitor = format!("127.0.0.1:{port}").parse().unwrap();
        let offset = schedule[done.len()].0 - 8.0;
        let mut builder = Relay::start(monitor, 2000 + episode_seed)
            .max_duration(Duration::from_secs_f64(flight_s + 60.0));
        for &(a, b) in &schedule[done.len()..] {
            builder = builder.cut(
                Duration::from_secs_f64(a - offset),
                Duration::from_secs_f64(b - offset),
            );
        }
        let relay = builder.run();
        let started = std::time::Instant::now();
        let logs = TempDir::new("link-cuts-logs");
        let r = through(
            &relay,
            port,
            RehearseArgs {
                seed: episode_seed,
                realtime: true,
                nominal_only: true,
                config: Some(cfg.clone()),
                decision_log_dir: Some(logs.path().to_path_buf()),
                ..RehearseArgs::default()
            },
        );
        let flown = started.elapsed().as_secs_f64();
        relay.stop();
        let nominal = &r[0];
        let log = read_log(logs.path(), nominal.episode, "nominal");
        let (lost, recovered) = (
            count_events(&log, "link_lost"),
            count_events(&log, "link_recovered"),
        );
        // A cut that ends 3 s before the mission does is one loss and one recovery; a
        // cut still under way when the mission ends may be a loss without recovery.
        let end = nominal.mission_s.min(flown);
        let shifted: Vec<(f64, f64)> = schedule[done.len()..]
            .iter()
            .map(|&(a, b)| (a - offset, b - offset))
            .collect();
        let inside: Vec<(f64, f64)> = shifted
            .iter()
            .copied()
            .filter(|&(_, b)| b + 3.0 < end)
            .collect();
        let partial = shifted
            .iter()
            .filter(|&&(a, b)| a < end && b + 3.0 >= end)
            .count();
        println!(
            "cuts seed {episode_seed}: mission {:.0} s, cuts inside {:?} (+{partial} under way at the end), link lost {lost}, recovered {recovered}, alarm {:?}, outcome {}",
            nominal.mission_s, inside, nominal.alarm_s, nominal.outcome
        );
        assert!(
            nominal.alarm_s.is_none(),
            "a cut raised an alarm: {nominal:?}"
        );
        assert!(
            (inside.len()..=inside.len() + partial).contains(&lost)
                && (inside.len()..=lost).contains(&recovered),
            "every cut is one loss and one recovery: {} cuts (+{partial} at the end), {lost} lost, {recovered} recovered",
            inside.len()
        );
        done.extend(inside);
        episode_seed += 1;
        assert!(episode_seed < seed + 20, "cuts never fitted into a mission");
    }
    println!(
        "{} cuts of 2–8 s: every one reported lost and recovered, no false alarm",
        done.len()
    );
}

/// One MAVLink 2 frame from `system`/`component`.
/// One MAVLink 2 frame of `(header, message)` with sequence number `seq`.
fn wire(
    (mut header, msg): (driftguard::link::MavHeader, driftguard::link::MavMessage),
    seq: u8,
) -> Vec<u8> {
    header.sequence = seq;
    let mut wire = Vec::new();
    mavlink::write_versioned_msg(&mut wire, mavlink::MavlinkVersion::V2, header, &msg).unwrap();
    wire
}

/// The stranger's repertoire (issue 11, defect 5): the vehicle's own identity from
/// another address (autopilot heartbeats of system 1 and of system 7), GPS fixes
/// stamped 0 and 2⁶⁴−1, forged "accepted" and IN_PROGRESS acks for the fallback.
fn stranger_frames() -> Vec<Vec<u8>> {
    use driftguard::link::peer::SyntheticAutopilot;
    use driftguard::link::vocab::{Command, CommandResult};
    let (one, seven) = (
        SyntheticAutopilot { system_id: 1 },
        SyntheticAutopilot { system_id: 7 },
    );
    let fallback = Command::SetEkfSourceSet { set: 2 };
    let (lat, lon, alt_mm) = (473_977_420, 85_455_940, 500_000);
    vec![
        wire(one.heartbeat(4), 0),
        wire(seven.heartbeat(4), 0),
        wire(one.gps_fix_3d(0, lat, lon, alt_mm), 1),
        wire(one.gps_fix_3d(u64::MAX, lat, lon, alt_mm), 2),
        wire(one.command_ack(&fallback, CommandResult::Accepted), 3),
        wire(one.command_ack(&fallback, CommandResult::InProgress), 4),
        wire(seven.command_ack(&fallback, CommandResult::Accepted), 1),
    ]
}

/// A drift rehearsal through a lossless relay, optionally with the stranger sending
/// its repertoire to the monitor every 20 ms; the decision logs (`*.jsonl`) by name
/// and what the stranger received.
fn rehearse_with_stranger(stranger: bool) -> (Vec<(String, String)>, Vec<EpisodeResult>, usize) {
    let dir = TempDir::new("link-stranger");
    let port = free_port();
    let monitor = format!("127.0.0.1:{port}").parse().unwrap();
    let relay = Relay::start(monitor, 3)
        .max_duration(Duration::from_secs(300))
        .run();
    let stop = std::sync::atomic::AtomicBool::new(false);
    let frames = stranger_frames();
    let (results, sent) = std::thread::scope(|s| {
        let injector = s.spawn(|| {
            let mut sent = 0u64;
            // The flood starts once the monitor has answered the vehicle (it has
            // pinned it): a stranger that impersonates the vehicle's exact identity
            // before the vehicle is heard is the case of the next test.
            while stranger
                && relay.stats().b_to_a.forwarded == 0
                && !stop.load(std::sync::atomic::Ordering::SeqCst)
            {
                std::thread::sleep(Duration::from_millis(2));
            }
            while stranger && !stop.load(std::sync::atomic::Ordering::SeqCst) {
                for f in &frames {
                    sent += u64::from(relay.stranger().send_to_b(f));
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            sent
        });
        let results = through(
            &relay,
            port,
            RehearseArgs {
                attack: "drift".to_owned(),
                attacked_only: true,
                decision_log_dir: Some(dir.path().to_path_buf()),
                ..RehearseArgs::default()
            },
        );
        stop.store(true, std::sync::atomic::Ordering::SeqCst);
        (results, injector.join().unwrap())
    });
    assert_eq!(sent > 0, stranger);
    let mut received = 0;
    while relay.stranger().recv(Duration::from_millis(50)).is_some() {
        received += 1;
    }
    relay.stop();
    let logs = decision_logs(dir.path());
    (logs, results, received)
}

/// The decisions of a log: every line but the ones that count what arrived (the
/// stranger's frames are counted, as they should be).
fn decisions(log: &str) -> Vec<&str> {
    log.lines()
        .filter(|l| !l.contains("\"event\":\"stopped\""))
        .collect()
}

#[test]
fn a_stranger_flooding_the_monitor_changes_no_decision_and_receives_nothing() {
    let (clean, clean_results, _) = rehearse_with_stranger(false);
    let (probed, probed_results, received) = rehearse_with_stranger(true);
    assert_eq!(received, 0, "the stranger was sent something");
    assert_eq!(clean.len(), probed.len());
    for ((name, a), (_, b)) in clean.iter().zip(&probed) {
        let (a, b) = (decisions(a), decisions(b));
        if let Some(i) = (0..a.len().max(b.len())).find(|&i| a.get(i) != b.get(i)) {
            panic!(
                "{name}: the stranger changed a decision at line {i}:\n  clean:  {:?}\n  probed: {:?}",
                a.get(i),
                b.get(i)
            );
        }
    }
    let ticks = |r: &[EpisodeResult]| r.iter().map(|e| e.ticks).collect::<Vec<_>>();
    assert_eq!(ticks(&clean_results), ticks(&probed_results));
    assert!(
        probed_results
            .iter()
            .any(|r| r.alarm_s.is_some() && acknowledged(r))
    );
}

#[test]
fn a_cut_over_the_connect_loses_every_first_request_and_the_monitor_asks_again() {
    // Issue 11, defect 2, through the relay: the monitor's uplink is cut for the first
    // 4 s (the SITL's heartbeats still reach it), so its first stream requests and
    // HOME_POSITION requests are all lost. Asked again, the mission ticks and the drift
    // is alarmed.
    let dir = TempDir::new("link-connect-cut");
    let port = free_port();
    let monitor = format!("127.0.0.1:{port}").parse().unwrap();
    let relay = Relay::start(monitor, 4)
        .cut_b_to_a(Duration::ZERO, Duration::from_secs(4))
        .max_duration(Duration::from_secs(300))
        .run();
    let r = through(
        &relay,
        port,
        RehearseArgs {
            attack: "drift".to_owned(),
            attacked_only: true,
            lockstep_timeout_ms: 200,
            decision_log_dir: Some(dir.path().to_path_buf()),
            ..RehearseArgs::default()
        },
    );
    let stats = relay.stop();
    assert!(stats.b_to_a.cut > 0 && stats.a_to_b.cut == 0, "{stats:?}");
    let r = &r[0];
    assert!(r.ticks > 50, "asked again, the monitor ticks: {r:?}");
    assert!(r.alarm_s.is_some() && acknowledged(r), "{r:?}");
}

#[test]
fn a_stranger_heard_before_the_vehicle_is_left_once_it_falls_quiet() {
    // Issue 11, defect 5(d): the stranger's autopilot heartbeats of system 1 reach the
    // monitor first (the vehicle's side of the relay is cut for the first second), then
    // the stranger falls quiet; the vehicle's own heartbeat moves the pin 3 s later and
    // the mission is monitored, alarmed and its fallback acknowledged.
    let dir = TempDir::new("link-stranger-first");
    let port = free_port();
    let monitor = format!("127.0.0.1:{port}").parse().unwrap();
    let relay = Relay::start(monitor, 5)
        .cut(Duration::ZERO, Duration::from_millis(1_000))
        .max_duration(Duration::from_secs(300))
        .run();
    let heartbeat = stranger_frames().swap_remove(0);
    let results = std::thread::scope(|s| {
        s.spawn(|| {
            let start = std::time::Instant::now();
            while start.elapsed() < Duration::from_millis(600) {
                relay.stranger().send_to_b(&heartbeat);
                std::thread::sleep(Duration::from_millis(10));
            }
        });
        through(
            &relay,
            port,
            RehearseArgs {
                attack: "drift".to_owned(),
                attacked_only: true,
                lockstep_timeout_ms: 200,
                decision_log_dir: Some(dir.path().to_path_buf()),
                ..RehearseArgs::default()
            },
        )
    });
    let mut received = 0;
    while relay.stranger().recv(Duration::from_millis(50)).is_some() {
        received += 1;
    }
    relay.stop();
    let r = &results[0];
    println!("stranger first: {received} datagrams to the stranger, {r:?}");
    assert!(
        r.ticks > 50 && r.alarm_s.is_some() && acknowledged(r),
        "{r:?}"
    );
}
