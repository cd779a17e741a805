//! The tlog reader and writer on the three real logs in `../shared/data/tlogs/` (see its
//! README): each decodes with the expected counts per message type, and a
//! writer → reader round trip is byte-identical.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use std::collections::BTreeMap;

use driftguard::link::tlog::{SkipCounts, TlogEntry, TlogReader, TlogWriter};

fn read(bytes: &[u8]) -> (Vec<TlogEntry>, SkipCounts) {
    let mut r = TlogReader::new(bytes);
    let entries: Vec<_> = r.by_ref().map(Result::unwrap).collect();
    (entries, r.skipped())
}

fn counts(entries: &[TlogEntry]) -> BTreeMap<&'static str, usize> {
    let mut m = BTreeMap::new();
    for e in entries {
        *m.entry(e.message_name()).or_insert(0) += 1;
    }
    m
}

fn rewrite(entries: &[TlogEntry]) -> Vec<u8> {
    let mut w = TlogWriter::new(Vec::new());
    for e in entries {
        w.write_frame(e.timestamp_raw, &e.frame).unwrap();
    }
    w.into_inner()
}

/// The shared tlogs (`../shared/data/tlogs`; each test first checks they are there).
fn tlogs() -> std::path::PathBuf {
    common::shared_data("tlogs").unwrap_or_default()
}

/// Decode, check counts, and round-trip one real log.
fn check(name: &str, records: usize, expect: &[(&str, usize)], skipped: SkipCounts) {
    let original = std::fs::read(tlogs().join(name)).unwrap();
    let (entries, got_skipped) = read(&original);
    assert_eq!(entries.len(), records, "{name}: records");
    assert_eq!(got_skipped, skipped, "{name}: skipped");
    let c = counts(&entries);
    for (msg, n) in expect {
        assert_eq!(c.get(msg), Some(n), "{name}: {msg}");
    }
    // Round trip: what the writer writes, the reader reads back identically, and
    // writing that again gives the same bytes.
    let first = rewrite(&entries);
    let (again, none) = read(&first);
    assert_eq!(
        none,
        SkipCounts::default(),
        "{name}: rewritten log is clean"
    );
    assert_eq!(again.len(), entries.len());
    for (a, b) in again.iter().zip(&entries) {
        assert_eq!(a.timestamp_raw, b.timestamp_raw);
        assert_eq!(a.frame, b.frame);
        assert_eq!(a.message, b.message);
    }
    assert_eq!(rewrite(&again), first, "{name}: second rewrite");
    if skipped == SkipCounts::default() {
        assert_eq!(
            first, original,
            "{name}: a clean log rewrites byte for byte"
        );
    }
}

#[test]
fn rust_mavlink_log_decodes_whole() {
    if common::shared_data("tlogs").is_none() {
        return;
    }
    check(
        "rust-mavlink-log.tlog",
        1426,
        &[
            ("HEARTBEAT", 46),
            ("GPS_RAW_INT", 37),
            ("GLOBAL_POSITION_INT", 36),
            ("NAMED_VALUE_FLOAT", 284),
            ("PARAM_REQUEST_READ", 230),
        ],
        SkipCounts::default(),
    );
}

#[test]
fn ardusub_log_decodes_mavlink2_with_extensions() {
    if common::shared_data("tlogs").is_none() {
        return;
    }
    check(
        "ardusub-small.tlog",
        35_912,
        &[
            ("HEARTBEAT", 1056),
            ("GPS_RAW_INT", 528),
            ("GPS_INPUT", 1011),
            ("GLOBAL_POSITION_INT", 792),
            ("EKF_STATUS_REPORT", 792),
            ("HOME_POSITION", 1),
            ("COMMAND_ACK", 9),
        ],
        SkipCounts {
            bad_crc: 4,
            ..SkipCounts::default()
        },
    );
}

#[test]
fn dronekit_log_decodes_mavlink1_and_skips_what_it_must() {
    if common::shared_data("tlogs").is_none() {
        return;
    }
    // 1314 frames of message id 142 carry a CRC for a 2015 definition that the
    // current dialect no longer matches; the last record is cut short (19 bytes).
    check(
        "dronekit-flight-replay.tlog",
        75_477,
        &[
            ("HEARTBEAT", 2421),
            ("GPS_RAW_INT", 2858),
            ("GLOBAL_POSITION_INT", 2833),
            ("COMMAND_ACK", 2),
            ("STATUSTEXT", 25),
        ],
        SkipCounts {
            bad_crc: 1314,
            truncated_bytes: 19,
            ..SkipCounts::default()
        },
    );
}

#[test]
fn extension_fields_survive_decoding() {
    if common::shared_data("tlogs").is_none() {
        return;
    }
    use driftguard::link::MavMessage;
    let original = std::fs::read(tlogs().join("ardusub-small.tlog")).unwrap();
    let (entries, _) = read(&original);
    let v2 = entries
        .iter()
        .filter(|e| e.version == driftguard::link::MavlinkVersion::V2)
        .count();
    assert_eq!(v2, entries.len(), "the ArduSub log is MAVLink 2 throughout");
    let gps: Vec<_> = entries
        .iter()
        .filter_map(|e| match &e.message {
            MavMessage::GPS_RAW_INT(g) => Some(g),
            _ => None,
        })
        .collect();
    assert!(gps.iter().any(|g| g.lat != 0));
    let (dk, _) = read(&std::fs::read(tlogs().join("dronekit-flight-replay.tlog")).unwrap());
    assert!(
        dk.iter()
            .all(|e| e.version == driftguard::link::MavlinkVersion::V1)
    );
}

/// Property (seeded, deterministic): records separated by random garbage that holds no
/// frame marker are all recovered, in order, and every garbage byte is counted.
#[test]
fn garbage_between_records_is_skipped_and_counted() {
    if common::shared_data("tlogs").is_none() {
        return;
    }
    use driftguard::link::encode;
    use driftguard::link::vocab::{Identity, Severity};
    use driftguard::link::{MavlinkVersion, dialect};
    use driftguard_sitl::rng;
    use rand_core::RngCore;

    let mut r = rng::seeded(6);
    let mut log = Vec::new();
    let mut expected = Vec::new();
    let mut garbage = 0u64;
    let mut ts = 1_000_000u64;
    for i in 0..400u32 {
        let msg = match i % 3 {
            0 => encode::heartbeat(),
            1 => driftguard::link::MavMessage::GPS_RAW_INT(dialect::GPS_RAW_INT_DATA {
                lat: (r.next_u32() % 1_800_000_000) as i32 - 900_000_000,
                h_acc: r.next_u32() % 10_000,
                ..dialect::GPS_RAW_INT_DATA::DEFAULT
            }),
            _ => encode::statustext(Severity::Info, &format!("record {i}"), 0)
                .unwrap()
                .remove(0),
        };
        let version = if r.next_u32().is_multiple_of(4) {
            MavlinkVersion::V1
        } else {
            MavlinkVersion::V2
        };
        let frame =
            encode::frame_bytes(Identity::autopilot(1).header(i as u8), version, &msg).unwrap();
        // Timestamps without marker bytes, so garbage cannot borrow one.
        ts += 1_000;
        while ts.to_be_bytes().iter().any(|b| matches!(b, 0xFD | 0xFE)) {
            ts += 4;
        }
        log.extend_from_slice(&ts.to_be_bytes());
        log.extend_from_slice(&frame);
        expected.push((ts, frame));
        for _ in 0..r.next_u32() % 25 {
            let b = loop {
                let b = (r.next_u32() & 0xFF) as u8;
                if !matches!(b, 0xFD | 0xFE) {
                    break b;
                }
            };
            log.push(b);
            garbage += 1;
        }
    }
    let (entries, skipped) = read(&log);
    assert_eq!(entries.len(), expected.len());
    for (e, (ts, frame)) in entries.iter().zip(&expected) {
        assert_eq!((&e.timestamp_raw, &e.frame), (ts, frame));
    }
    // A tail of garbage shorter than a record is "truncated", not garbage.
    assert_eq!(
        skipped.garbage_bytes + skipped.truncated_bytes,
        garbage,
        "{skipped:?}"
    );
    assert_eq!(skipped.frames(), 0, "{skipped:?}");
}
