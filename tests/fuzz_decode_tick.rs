//! Deterministic mutation fuzzing of decode → tick: mutated frames of every message
//! type the monitor reads (HEARTBEAT, GPS_RAW_INT with its MAVLink 2 extensions,
//! GLOBAL_POSITION_INT, ADSB_VEHICLE, HOME_POSITION, COMMAND_ACK, SIM_STATE,
//! EKF_STATUS_REPORT; MAVLink 1 and 2) go through the real parse path: wire bytes →
//! the mavlink crate's reader → `TelemetryDecoder` → the daemon's `Core` with the real
//! `TickBrain`, decision log at tick level.
//!
//! Mutations (seeded ChaCha8 from `driftguard_sitl::rng`, so the same seed gives the
//! same frames on every platform): payload bit flips, field-boundary values written
//! over a 1/2/4/8-byte slot (0, all ones, i32::MIN/MAX, f32 NaN/±∞/huge, i8/i16
//! extremes), random payloads, payload truncation, wire-level damage (length-byte lies,
//! truncated frames, flipped bytes with the CRC left as it was, two frames glued),
//! sequence jumps, other system and component ids.
//!
//! Asserts: no panic; every decision-log line is one JSON object with no NaN or
//! infinity in it; the core's frame counter equals the frames handed to it and the
//! log's line counter equals the lines written; the same seed gives the same log bytes.
//!
//! `DRIFTGUARD_FUZZ_FRAMES=N` changes the number of frames (default 100,000; see
//! `scripts/soak.sh` for millions).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::Shared;

use driftguard::cli::monitor::{brain_config, core_config};
use driftguard::config::{MonitorConfig, Overrides};
use driftguard::daemon::{Core, TickBrain};
use driftguard::link::frame::Outbox;
use driftguard::link::peer::SyntheticAutopilot;
use driftguard::link::{MavHeader, MavMessage, MavlinkVersion};
use driftguard::monitor::decision_log::{DecisionLog, LogLevel};
use driftguard_sitl::rng::{self, Rng};
use mavlink::Message as _;

/// Message ids the monitor reads, besides the synthetic autopilot's own four.
const EXTRA_IDS: [u32; 4] = [246, 77, 108, 193]; // ADSB_VEHICLE, COMMAND_ACK, SIM_STATE, EKF_STATUS_REPORT

struct Outcome {
    log: Vec<u8>,
    fed: u64,
    parsed_ok: u64,
    ticks: u64,
}

fn below(r: &mut Rng, n: u64) -> u64 {
    ((rng::uniform(r) * n as f64) as u64).min(n - 1)
}

fn base_messages(ap: &SyntheticAutopilot, i: u64) -> Vec<(MavHeader, MavMessage)> {
    let lat = 473_977_420 + (i % 5000) as i32 * 10;
    let mut v = vec![
        ap.heartbeat(4),
        ap.home_position(473_977_420, 85_455_940, 488_000),
        ap.gps_fix_3d(1_000_000 + i * 200_000, lat, 85_455_940, 508_000),
        ap.global_position(
            u32::try_from((1_000_000 + i * 200_000) / 1000).unwrap_or(u32::MAX),
            lat,
            85_455_940,
            508_000,
            20_000,
            55,
        ),
    ];
    for id in EXTRA_IDS {
        let m = MavMessage::default_message_from_id(id).unwrap();
        v.push((v[0].0, m));
    }
    v
}

const BOUNDARY_4: [u32; 9] = [
    0,
    u32::MAX,
    0x8000_0000,
    0x7fff_ffff,
    0x7fc0_0000, // f32 NaN
    0x7f80_0000, // +inf
    0xff80_0000, // -inf
    0x7f7f_ffff, // f32::MAX
    1,
];

fn mutate_payload(r: &mut Rng, p: &mut Vec<u8>) {
    if p.is_empty() {
        return;
    }
    match below(r, 6) {
        0 => {
            for _ in 0..=below(r, 3) {
                let bit = below(r, p.len() as u64 * 8) as usize;
                p[bit / 8] ^= 1 << (bit % 8);
            }
        }
        1 | 2 => {
            let width = [1usize, 2, 4, 8][below(r, 4) as usize].min(p.len());
            let at = below(r, (p.len() - width + 1) as u64) as usize;
            let v: u64 = match width {
                1 => [0u64, 0xff, 0x80, 0x7f][below(r, 4) as usize],
                2 => [0u64, 0xffff, 0x8000, 0x7fff][below(r, 4) as usize],
                4 => u64::from(BOUNDARY_4[below(r, BOUNDARY_4.len() as u64) as usize]),
                _ => [0u64, u64::MAX, 0x7ff8_0000_0000_0000, 0x8000_0000_0000_0000]
                    [below(r, 4) as usize],
            };
            p[at..at + width].copy_from_slice(&v.to_le_bytes()[..width]);
        }
        3 => {
            for b in p.iter_mut() {
                *b = below(r, 256) as u8;
            }
        }
        4 => {
            let keep = below(r, p.len() as u64) as usize;
            p.truncate(keep);
        }
        _ => {
            // Leave the payload alone: only the header / wire mutations apply.
        }
    }
}

fn mutate_wire(r: &mut Rng, bytes: &mut Vec<u8>, other: &[u8]) {
    match below(r, 5) {
        0 if bytes.len() > 1 => bytes[1] = below(r, 256) as u8, // length-byte lie
        1 => {
            let keep = below(r, bytes.len() as u64) as usize;
            bytes.truncate(keep);
        }
        2 if !bytes.is_empty() => {
            let at = below(r, bytes.len() as u64) as usize;
            bytes[at] ^= 1 << below(r, 8);
        }
        3 => bytes.extend_from_slice(other), // two frames in one buffer
        _ => bytes.insert(0, [0xfe, 0xfd, 0x00][below(r, 3) as usize]), // a stray start byte
    }
}

fn run(seed: u64, frames: u64) -> Outcome {
    let cfg = MonitorConfig::load(None, &Overrides::default()).unwrap();
    let brain = TickBrain::from_config(&brain_config(&cfg)).unwrap();
    let shared = Shared::default();
    let log = DecisionLog::new(Box::new(shared.clone()), LogLevel::Tick);
    let mut core = Core::new(core_config(&cfg), brain, log).unwrap();
    let ap = SyntheticAutopilot { system_id: 1 };
    let mut out = Outbox::default();
    let mut r = rng::seeded(seed);
    let (mut fed, mut parsed_ok) = (0u64, 0u64);
    let mut seq: u8 = 0;
    let mut now_us = 0u64;
    let mut payload = vec![0u8; 255];
    let mut i = 0u64;
    while fed < frames {
        i += 1;
        now_us += 40_000;
        let base = base_messages(&ap, i);
        // Mostly the tick's own traffic, in order, so that ticks happen.
        let pick = if rng::uniform(&mut r) < 0.5 {
            [0usize, 1, 3, 2][(i % 4) as usize]
        } else {
            below(&mut r, base.len() as u64) as usize
        };
        let (mut header, msg) = base[pick].clone();
        let version = if rng::uniform(&mut r) < 0.2 {
            MavlinkVersion::V1
        } else {
            MavlinkVersion::V2
        };
        // Header mutations: sequence jumps, other systems / components.
        seq = seq.wrapping_add(1);
        header.sequence = if rng::uniform(&mut r) < 0.05 {
            below(&mut r, 256) as u8
        } else {
            seq
        };
        if rng::uniform(&mut r) < 0.05 {
            header.system_id = below(&mut r, 256) as _;
        }
        if rng::uniform(&mut r) < 0.05 {
            header.component_id = below(&mut r, 256) as u8;
        }
        // Payload mutation (the frame stays CRC-valid: it is re-serialised).
        let mutated = if rng::uniform(&mut r) < 0.7 {
            let n = msg.ser(version, &mut payload);
            let mut p = payload[..n].to_vec();
            mutate_payload(&mut r, &mut p);
            MavMessage::parse(version, msg.message_id(), &p).ok()
        } else {
            Some(msg)
        };
        let Some(msg) = mutated else {
            continue;
        };
        let mut wire = Vec::new();
        mavlink::write_versioned_msg(&mut wire, version, header, &msg).unwrap();
        if rng::uniform(&mut r) < 0.15 {
            let mut other = Vec::new();
            let (h2, m2) = &base[below(&mut r, base.len() as u64) as usize];
            mavlink::write_versioned_msg(&mut other, MavlinkVersion::V2, *h2, m2).unwrap();
            mutate_wire(&mut r, &mut wire, &other);
        }
        // The crate's reader over just these bytes, as the link reads a datagram.
        let mut reader = mavlink::MavlinkReader::new(&wire[..]);
        for _ in 0..4 {
            match reader.read_any_message::<MavMessage>() {
                Ok(frame) => {
                    parsed_ok += 1;
                    fed += 1;
                    // Now and then the vehicle's clock jumps (sequence of times is the
                    // core's; the fix's own time_usec is mutated above).
                    let t = if rng::uniform(&mut r) < 0.01 {
                        below(&mut r, 1 << 40)
                    } else {
                        now_us
                    };
                    core.on_frame(
                        driftguard::time::MonitorUs::from_us(t.max(now_us)),
                        &frame,
                        &mut out,
                    )
                    .unwrap();
                    out.clear();
                }
                Err(_) => break,
            }
        }
        if i.is_multiple_of(25) {
            core.on_timer(driftguard::time::MonitorUs::from_us(now_us), &mut out)
                .unwrap();
            out.clear();
        }
    }
    core.on_shutdown(driftguard::time::MonitorUs::from_us(now_us), &mut out)
        .unwrap();
    core.finish().unwrap();
    assert_eq!(core.stats().frames, fed, "the core counted every frame");
    let log = shared.bytes();
    let lines = log.split(|&b| b == b'\n').filter(|l| !l.is_empty()).count() as u64;
    assert_eq!(core.log_lines(), lines, "the log counted every line");
    let ticks = driftguard::daemon::Brain::ticks(core.brain());
    Outcome {
        log,
        fed,
        parsed_ok,
        ticks,
    }
}

fn check_log(log: &[u8]) {
    let text = std::str::from_utf8(log).expect("UTF-8");
    for (n, line) in text.lines().enumerate() {
        let v: serde_json::Value =
            serde_json::from_str(line).unwrap_or_else(|e| panic!("line {}: {e}: {line}", n + 1));
        assert!(v.is_object(), "line {}: not an object", n + 1);
        for bad in ["NaN", "inf"] {
            assert!(!line.contains(bad), "line {}: {bad}: {line}", n + 1);
        }
    }
}

#[test]
fn mutated_frames_through_decode_and_tick() {
    let frames = std::env::var("DRIFTGUARD_FUZZ_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100_000u64);
    let t0 = std::time::Instant::now();
    let a = run(0x5eed, frames);
    check_log(&a.log);
    eprintln!(
        "fuzz: {} frames parsed and fed ({} ok), {} ticks, {} log bytes, {:.1} s",
        a.fed,
        a.parsed_ok,
        a.ticks,
        a.log.len(),
        t0.elapsed().as_secs_f64()
    );
    assert!(a.fed >= frames);
    assert!(
        a.ticks > 1000,
        "the fuzzed traffic still ticks: {}",
        a.ticks
    );
}

#[test]
fn the_same_seed_gives_the_same_log() {
    let a = run(7, 20_000);
    let b = run(7, 20_000);
    assert_eq!(a.fed, b.fed);
    assert!(a.log == b.log, "same seed, different decision log");
    let c = run(8, 20_000);
    assert!(c.log != a.log, "another seed, another run");
}
