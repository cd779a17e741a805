//! The seeded fault-injection relay (`tests/common/relay.rs`): its self-tests (loss
//! within binomial bounds, cuts drop everything, duplication, reordering, the stranger,
//! determinism for a seed), then end to end: a lockstep rehearsal (the bundled SITL and
//! the monitor, real `Link`s over loopback UDP) through the relay.
//! Every wait has a deadline; the relay stops by itself.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::relay::{Relay, selftest::pump};
use common::{TempDir, decision_logs, free_port};

use std::net::UdpSocket;
use std::time::Duration;

use driftguard::cli::rehearse::{RehearseArgs, rehearse};

fn pair() -> (UdpSocket, UdpSocket) {
    (
        UdpSocket::bind("127.0.0.1:0").unwrap(),
        UdpSocket::bind("127.0.0.1:0").unwrap(),
    )
}

/// |k − np| ≤ 5 √(np(1 − p)) + 1: a five-sigma binomial bound.
fn within_binomial(k: u64, n: u64, p: f64) -> bool {
    let (n, k) = (n as f64, k as f64);
    (k - n * p).abs() <= 5.0 * (n * p * (1.0 - p)).sqrt() + 1.0
}

#[test]
fn loss_matches_the_rate_and_a_seed_repeats_its_decisions() {
    let n = 4000u32;
    let mut runs = Vec::new();
    for _ in 0..2 {
        let (a, b) = pair();
        let relay = Relay::start(b.local_addr().unwrap(), 42)
            .drop(0.3, 0.0)
            .max_duration(Duration::from_secs(60))
            .run();
        let got = pump(&relay, &b, &a, n, Duration::from_secs(5));
        let s = relay.stop().a_to_b;
        assert_eq!(s.received, u64::from(n), "{s:?}");
        assert!(within_binomial(s.dropped, u64::from(n), 0.3), "{s:?}");
        assert_eq!(s.dropped + s.forwarded, s.received);
        assert_eq!(got.len() as u64, s.forwarded, "loopback loses nothing");
        runs.push(got);
    }
    assert_eq!(runs[0], runs[1], "same seed, same datagrams dropped");
    let (a, b) = pair();
    let relay = Relay::start(b.local_addr().unwrap(), 43)
        .drop(0.3, 0.0)
        .run();
    let other = pump(&relay, &b, &a, n, Duration::from_secs(5));
    assert_ne!(other, runs[0], "another seed drops others");
}

#[test]
fn duplication_and_reordering() {
    let n = 3000u32;
    let (a, b) = pair();
    let relay = Relay::start(b.local_addr().unwrap(), 7)
        .duplicate(0.1)
        .reorder(0.1)
        .run();
    let got = pump(&relay, &b, &a, n, Duration::from_secs(5));
    let s = relay.stop().a_to_b;
    assert!(
        within_binomial(s.duplicated, u64::from(n), 0.1 * 0.9),
        "{s:?}"
    );
    assert!(s.reordered > 100, "{s:?}");
    assert_eq!(got.len() as u64, s.forwarded);
    let dups = got.len() - {
        let mut u = got.clone();
        u.sort_unstable();
        u.dedup();
        u.len()
    };
    assert_eq!(dups as u64, s.duplicated);
    assert!(
        got.windows(2).any(|w| w[1] < w[0]),
        "some arrive out of order"
    );
}

#[test]
fn a_cut_drops_everything_both_ways_and_the_stranger_reaches_both_sides() {
    let (a, b) = pair();
    let relay = Relay::start(b.local_addr().unwrap(), 1)
        .cut(Duration::ZERO, Duration::from_secs(3600))
        .run();
    let got = pump(&relay, &b, &a, 500, Duration::from_millis(300));
    assert!(got.is_empty());
    // B answers towards the relay: cut as well.
    b.send_to(b"back", relay.addr()).unwrap();
    b.send_to(b"back", relay.addr()).unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    while relay.stats().a_to_b.cut < 500 && std::time::Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    let s = relay.stats();
    assert_eq!(s.a_to_b.cut, 500, "{s:?}");
    assert_eq!(s.a_to_b.forwarded, 0);
    // The stranger: straight to B, and to A once A has spoken.
    let stranger = relay.stranger();
    assert!(stranger.send_to_b(b"hello b"));
    b.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let mut buf = [0u8; 16];
    let (k, from) = b.recv_from(&mut buf).unwrap();
    assert_eq!(&buf[..k], b"hello b");
    assert_eq!(from, stranger.addr());
    assert!(stranger.send_to_a(b"hello a"));
    a.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let (k, _) = a.recv_from(&mut buf).unwrap();
    assert_eq!(&buf[..k], b"hello a");
}

fn rehearse_through(relay: Option<(f64, u64)>, dir: &std::path::Path) -> Vec<u64> {
    let base = RehearseArgs {
        attack: "drift".to_owned(),
        attacked_only: true,
        decision_log_dir: Some(dir.to_path_buf()),
        ..RehearseArgs::default()
    };
    let results = match relay {
        None => rehearse(&base).unwrap(),
        Some((loss, seed)) => {
            let port = free_port();
            let monitor = format!("127.0.0.1:{port}").parse().unwrap();
            let r = Relay::start(monitor, seed)
                .drop(loss, loss)
                .max_duration(Duration::from_secs(240))
                .run();
            let out = rehearse(&RehearseArgs {
                sitl_connect: Some(format!("udpout:{}", r.addr())),
                monitor_connect: Some(format!("udpin:127.0.0.1:{port}")),
                ..base
            })
            .unwrap();
            let s = r.stop();
            if loss == 0.0 {
                assert_eq!(s.a_to_b.dropped + s.b_to_a.dropped, 0);
            } else {
                assert!(s.a_to_b.dropped > 0 && s.b_to_a.dropped > 0, "{s:?}");
            }
            out
        }
    };
    results.iter().map(|r| r.ticks).collect()
}

#[test]
fn a_lossless_relay_changes_nothing_and_ten_percent_loss_still_completes() {
    let direct = TempDir::new("faults-direct");
    let relayed = TempDir::new("faults-relay");
    let lossy = TempDir::new("faults-lossy");
    let t0 = rehearse_through(None, direct.path());
    let t1 = rehearse_through(Some((0.0, 5)), relayed.path());
    assert_eq!(t0, t1);
    let (a, b) = (decision_logs(direct.path()), decision_logs(relayed.path()));
    assert!(!a.is_empty());
    assert!(a == b, "the same decision log through a lossless relay");
    let t2 = rehearse_through(Some((0.1, 5)), lossy.path());
    assert!(t2.iter().all(|&t| t > 50), "10 % loss still ticks: {t2:?}");
}
