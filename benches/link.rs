//! Link-layer costs: one received GPS_RAW_INT frame through the crate's parser and the
//! telemetry conversion (with a fresh `MavlinkReader`, which allocates its 16 KiB
//! buffer, and as `Link::recv` does it: payload parse + conversion) (the link's share of the tick latency budget), and a whole
//! real tlog through the reader and decoder (replay throughput).
//! Run: `cargo bench --bench link`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use driftguard::link::encode;
use driftguard::link::replay::{TelemetryTap, replay};
use driftguard::link::telemetry::TelemetryDecoder;
use driftguard::link::tlog::TlogReader;
use driftguard::link::vocab::Identity;
use driftguard::link::vocab::TargetSystem;
use driftguard::link::{MavMessage, MavlinkVersion, dialect};

fn gps_frame() -> Vec<u8> {
    let msg = MavMessage::GPS_RAW_INT(dialect::GPS_RAW_INT_DATA {
        time_usec: 0,
        lat: 473_977_420,
        lon: 85_455_940,
        alt: 488_000,
        eph: 90,
        epv: 140,
        vel: 520,
        cog: 18_000,
        fix_type: dialect::GpsFixType::GPS_FIX_TYPE_3D_FIX,
        satellites_visible: 12,
        h_acc: 800,
        v_acc: 1_400,
        ..dialect::GPS_RAW_INT_DATA::DEFAULT
    });
    encode::frame_bytes(Identity::autopilot(1).header(0), MavlinkVersion::V2, &msg).unwrap()
}

fn bench(c: &mut Criterion) {
    let frame = gps_frame();
    c.bench_function("link/gps_raw_frame_to_telemetry", |b| {
        let mut decoder = TelemetryDecoder::new(TargetSystem::Fixed(1));
        b.iter(|| {
            let mut reader = mavlink::MavlinkReader::new(black_box(&frame[..]));
            let (header, msg) = reader.read_any_message::<MavMessage>().unwrap();
            black_box(decoder.decode(&header, &msg).unwrap());
        });
    });

    // What `Link::recv` does after the crate's framing: parse the payload, convert.
    let header = Identity::autopilot(1).header(0);
    let payload = frame[10..frame.len() - 2].to_vec();
    c.bench_function("link/gps_raw_payload_parse_and_decode", |b| {
        let mut decoder = TelemetryDecoder::new(TargetSystem::Fixed(1));
        b.iter(|| {
            let msg = <MavMessage as mavlink::Message>::parse(
                MavlinkVersion::V2,
                24,
                black_box(&payload),
            )
            .unwrap();
            black_box(decoder.decode(&header, &msg).unwrap());
        });
    });

    let root = std::env::var_os("DRIFTGUARD_DATA").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"),
        PathBuf::from,
    );
    let Ok(bytes) = std::fs::read(root.join("tlogs/ardusub-small.tlog")) else {
        eprintln!("bench link/replay: ../shared/data/tlogs absent (set DRIFTGUARD_DATA), skipped");
        return;
    };
    let mut group = c.benchmark_group("link/replay");
    group.throughput(Throughput::Bytes(bytes.len() as u64));
    group.sample_size(20);
    group.bench_function("ardusub_small_tlog", |b| {
        b.iter(|| {
            let mut reader = TlogReader::new(black_box(&bytes[..]));
            let mut sink = TelemetryTap::new(TargetSystem::FirstAutopilot);
            black_box(replay(&mut reader, &mut sink).unwrap());
        });
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
