use super::*;
use crate::time::VehicleUs;
use std::path::{Path, PathBuf};

// ---- a small DataFlash encoder for synthetic logs ----

/// A field value for the encoder: a number (scaled per its format character) or
/// a text.
#[derive(Clone, Copy)]
enum V {
    N(f64),
    S(&'static str),
}

fn put_text(out: &mut Vec<u8>, s: &str, len: usize) {
    let mut b = s.as_bytes().to_vec();
    b.resize(len, 0);
    out.extend_from_slice(&b);
}

fn encode(out: &mut Vec<u8>, ty: u8, v: V) {
    match (ty, v) {
        (b'b', V::N(x)) => out.extend((x as i8).to_le_bytes()),
        (b'B' | b'M', V::N(x)) => out.extend((x as u8).to_le_bytes()),
        (b'h', V::N(x)) => out.extend((x as i16).to_le_bytes()),
        (b'H', V::N(x)) => out.extend((x as u16).to_le_bytes()),
        (b'i', V::N(x)) => out.extend((x as i32).to_le_bytes()),
        (b'I', V::N(x)) => out.extend((x as u32).to_le_bytes()),
        (b'q', V::N(x)) => out.extend((x as i64).to_le_bytes()),
        (b'Q', V::N(x)) => out.extend((x as u64).to_le_bytes()),
        (b'f', V::N(x)) => out.extend((x as f32).to_le_bytes()),
        (b'd', V::N(x)) => out.extend(x.to_le_bytes()),
        (b'c', V::N(x)) => out.extend(((x * 100.0).round() as i16).to_le_bytes()),
        (b'C', V::N(x)) => out.extend(((x * 100.0).round() as u16).to_le_bytes()),
        (b'e', V::N(x)) => out.extend(((x * 100.0).round() as i32).to_le_bytes()),
        (b'E', V::N(x)) => out.extend(((x * 100.0).round() as u32).to_le_bytes()),
        (b'L', V::N(x)) => out.extend(((x * 1e7).round() as i32).to_le_bytes()),
        (b'n' | b'N' | b'Z', V::S(s)) => put_text(out, s, field_size(ty).unwrap()),
        _ => panic!("encoder: {} cannot hold that value", ty as char),
    }
}

/// A synthetic log under construction, with its record boundaries.
#[derive(Default)]
struct Log {
    bytes: Vec<u8>,
    formats: BTreeMap<u8, &'static str>,
    starts: Vec<usize>,
}

impl Log {
    fn new() -> Self {
        let mut log = Self::default();
        log.fmt_raw(
            FMT_TYPE,
            FMT_LEN as u8,
            "FMT",
            "BBnNZ",
            "Type,Length,Name,Format,Columns",
        );
        log
    }

    fn fmt_raw(&mut self, ty: u8, length: u8, name: &str, format: &str, labels: &str) {
        self.starts.push(self.bytes.len());
        self.bytes.extend([HEAD1, HEAD2, FMT_TYPE, ty, length]);
        put_text(&mut self.bytes, name, 4);
        put_text(&mut self.bytes, format, 16);
        put_text(&mut self.bytes, labels, 64);
    }

    fn fmt(&mut self, ty: u8, name: &str, format: &'static str, labels: &str) {
        let len = HEADER_LEN
            + format
                .bytes()
                .map(|c| field_size(c).unwrap())
                .sum::<usize>();
        self.fmt_raw(ty, len as u8, name, format, labels);
        self.formats.insert(ty, format);
    }

    fn rec(&mut self, ty: u8, values: &[V]) {
        let format = self.formats[&ty];
        assert_eq!(format.len(), values.len(), "type {ty}");
        self.starts.push(self.bytes.len());
        self.bytes.extend([HEAD1, HEAD2, ty]);
        for (c, v) in format.bytes().zip(values) {
            encode(&mut self.bytes, c, *v);
        }
    }

    /// Bytes that are no record (a header of a type with no format + payload).
    fn unknown(&mut self, payload_len: usize) {
        self.starts.push(self.bytes.len());
        self.bytes.extend([HEAD1, HEAD2, 250]);
        self.bytes.extend(std::iter::repeat_n(0x11, payload_len));
    }
}

use V::{N, S};

const IMU: u8 = 200;
const GPS: u8 = 201;
const GPA: u8 = 202;
const ATT: u8 = 203;
const BARO: u8 = 204;
const MODE: u8 = 205;
const ARM: u8 = 206;
const ORGN: u8 = 207;
const MSG: u8 = 208;
const EV: u8 = 209;

/// Samples per channel in the synthetic logs.
const K: usize = 50;

fn t_us(k: usize) -> f64 {
    1_000_000.0 + k as f64 * 20_000.0
}

/// A current-style log (one message per sensor with an `I` column): 3 IMUs,
/// 2 GNSS, 2 barometers, with `damage` adding an unknown-type record, a NaN
/// sample, a time-0 sample and an attitude going backwards.
fn modern_log(damage: bool) -> Log {
    let mut log = Log::new();
    log.fmt(210, "UNIT", "QbZ", "TimeUS,Id,Label");
    log.fmt(211, "MULT", "Qbd", "TimeUS,Id,Mult");
    log.fmt(212, "FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds");
    log.rec(210, &[N(0.0), N(115.0), S("m/s/s")]);
    log.rec(211, &[N(0.0), N(66.0), N(1e-3)]);
    log.fmt(
        IMU,
        "IMU",
        "QBffffff",
        "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
    );
    log.fmt(
        GPS,
        "GPS",
        "QBBBcLLeff",
        "TimeUS,I,Status,NSats,HDop,Lat,Lng,Alt,Spd,GCrs",
    );
    log.fmt(GPA, "GPA", "QBCCC", "TimeUS,I,HAcc,VAcc,SAcc");
    log.fmt(ATT, "ATT", "QccC", "TimeUS,Roll,Pitch,Yaw");
    log.fmt(BARO, "BARO", "QBf", "TimeUS,I,Press");
    log.fmt(MODE, "MODE", "QMBB", "TimeUS,Mode,ModeNum,Rsn");
    log.fmt(
        ARM,
        "ARM",
        "QBIBB",
        "TimeUS,ArmState,ArmChecks,Forced,Method",
    );
    log.fmt(ORGN, "ORGN", "QBLLe", "TimeUS,Type,Lat,Lng,Alt");
    log.fmt(MSG, "MSG", "QZ", "TimeUS,Message");
    log.fmt(EV, "EV", "QB", "TimeUS,Id");
    log.rec(
        212,
        &[N(0.0), N(f64::from(IMU)), S("s#EEEooo"), S("F-000000")],
    );
    log.rec(MSG, &[N(500_000.0), S("ArduCopter V4.5.0 (deadbeef)")]);
    for k in 0..K {
        let t = t_us(k);
        for i in 0..3 {
            let az = -9.81 - f64::from(i) * 0.01;
            log.rec(
                IMU,
                &[
                    N(t),
                    N(f64::from(i)),
                    N(0.0),
                    N(0.0),
                    N(0.0),
                    N(0.1),
                    N(-0.2),
                    N(az),
                ],
            );
        }
        if k % 5 == 0 {
            for i in 0..2 {
                let lat = 47.5 + f64::from(i);
                log.rec(
                    GPS,
                    &[
                        N(t),
                        N(f64::from(i)),
                        N(3.0),
                        N(12.0),
                        N(0.9),
                        N(lat),
                        N(8.25),
                        N(450.5),
                        N(3.5),
                        N(90.0),
                    ],
                );
                log.rec(GPA, &[N(t), N(f64::from(i)), N(0.5), N(0.8), N(0.2)]);
            }
        }
        log.rec(ATT, &[N(t), N(1.5), N(-2.0), N(350.0)]);
        for i in 0..2 {
            log.rec(BARO, &[N(t), N(f64::from(i)), N(101_325.0)]);
        }
        if k == 10 {
            log.rec(MODE, &[N(t), N(5.0), N(5.0), N(1.0)]);
            log.rec(ORGN, &[N(t), N(0.0), N(47.5), N(8.25), N(440.0)]);
        }
        if k == 20 {
            log.rec(ARM, &[N(t), N(1.0), N(0.0), N(0.0), N(1.0)]);
            log.rec(EV, &[N(t), N(10.0)]);
        }
        if damage && k == 25 {
            log.unknown(7);
        }
        if damage && k == 30 {
            log.rec(
                IMU,
                &[
                    N(t + 1.0),
                    N(0.0),
                    N(0.0),
                    N(0.0),
                    N(0.0),
                    N(f64::NAN),
                    N(0.0),
                    N(-9.8),
                ],
            );
            log.rec(
                IMU,
                &[
                    N(0.0),
                    N(0.0),
                    N(0.0),
                    N(0.0),
                    N(0.0),
                    N(0.0),
                    N(0.0),
                    N(-9.8),
                ],
            );
            log.rec(ATT, &[N(t - 500_000.0), N(0.0), N(0.0), N(0.0)]);
        }
    }
    log
}

#[test]
fn synthetic_multi_instance_log() {
    let log = modern_log(true);
    assert!(looks_like(&log.bytes));
    let r = read(&log.bytes).unwrap();
    let c = &r.counts;
    assert_eq!(c.records["imu"], 3 * K as u64 + 2);
    assert_eq!(
        c.instances["imu"],
        BTreeMap::from([(0, K as u64 + 2), (1, K as u64), (2, K as u64)])
    );
    assert_eq!(c.records["gnss"], 2 * (K as u64 / 5));
    assert_eq!(
        c.instances["gnss"],
        BTreeMap::from([(0, K as u64 / 5), (1, K as u64 / 5)])
    );
    assert_eq!(c.records["baro"], 2 * K as u64);
    assert_eq!(c.records["attitude"], K as u64 + 1);
    assert_eq!((c.unknown_type, c.skipped_bytes), (1, 10));
    assert_eq!(
        (c.rejected_values, c.bad_records, c.truncated),
        (1, 2, false)
    );

    assert_eq!(r.format, LogFormat::DataFlash);
    assert_eq!(r.firmware.as_deref(), Some("ArduCopter V4.5.0 (deadbeef)"));
    assert_eq!(r.imu.len(), K);
    assert_eq!(r.attitude.len(), K);
    assert_eq!(r.baro.len(), K);
    assert_eq!(r.gnss.len(), K / 5);
    let imu = r.imu[3];
    assert_eq!(imu.source, ImuSource::FlightLog);
    assert_eq!(imu.time_us, VehicleUs::from_us(t_us(3) as u64));
    let f = imu.specific_force_frd_m_s2;
    assert!((f[0] - 0.1).abs() < 1e-6 && (f[1] + 0.2).abs() < 1e-6 && (f[2] + 9.81).abs() < 1e-6);
    assert!(r.imu.windows(2).all(|w| w[0].time_us <= w[1].time_us));

    let g = r.gnss[1];
    assert_eq!(g.time_us, VehicleUs::from_us(t_us(5) as u64));
    assert!((g.lat_deg - 47.5).abs() < 1e-9 && (g.lon_deg - 8.25).abs() < 1e-9);
    assert!((g.alt_msl_m - 450.5).abs() < 1e-9);
    assert_eq!(g.fix_type, FixType::Fix3d);
    assert_eq!(g.satellites_visible, Some(12));
    assert!((g.hdop.unwrap() - 0.9).abs() < 1e-9);
    assert!((g.ground_speed_m_s.unwrap() - 3.5).abs() < 1e-6);
    assert!((g.course_deg.unwrap() - 90.0).abs() < 1e-6);
    assert!((g.h_acc_m.unwrap() - 0.5).abs() < 1e-9);
    assert!((g.v_acc_m.unwrap() - 0.8).abs() < 1e-9);
    assert!((g.vel_acc_m_s.unwrap() - 0.2).abs() < 1e-9);

    let a = r.attitude[0];
    assert!((a.roll_rad - 1.5f64.to_radians()).abs() < 1e-9);
    assert!((a.pitch_rad + 2.0f64.to_radians()).abs() < 1e-9);
    assert!(
        (a.yaw_rad + 10.0f64.to_radians()).abs() < 1e-9,
        "350° is −10°"
    );
    assert!((r.baro[0].pressure_hpa - 1013.25).abs() < 1e-9);

    assert_eq!(r.modes.len(), 1);
    assert_eq!(
        (r.modes[0].custom_mode, r.modes[0].name.as_str()),
        (5, "LOITER")
    );
    assert_eq!(
        r.armed,
        vec![ArmedChange {
            time_us: t_us(20) as u64,
            armed: true
        }]
    );
    let o = r.origin.unwrap();
    assert_eq!(o.time_us, t_us(10) as u64);
    assert!((o.lat_deg - 47.5).abs() < 1e-9 && (o.alt_msl_m - 440.0).abs() < 1e-9);
}

#[test]
fn synthetic_old_style_log() {
    // ArduPilot ≤ 3.3: instances by name, TimeMS, GPS boot time in `T`, untimed
    // MODE and EV.
    let mut log = Log::new();
    log.fmt(1, "ATT", "IccC", "TimeMS,Roll,Pitch,Yaw");
    log.fmt(3, "MODE", "Mh", "Mode,ThrCrs");
    log.fmt(13, "EV", "B", "Id");
    log.fmt(
        130,
        "GPS",
        "BIHBcLLeeEefI",
        "Status,TimeMS,Week,NSats,HDop,Lat,Lng,RelAlt,Alt,Spd,GCrs,VZ,T",
    );
    log.fmt(
        131,
        "IMU",
        "Iffffff",
        "TimeMS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
    );
    log.fmt(132, "MSG", "Z", "Message");
    log.fmt(
        135,
        "IMU2",
        "Iffffff",
        "TimeMS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
    );
    log.fmt(
        149,
        "IMU3",
        "Iffffff",
        "TimeMS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
    );
    log.fmt(136, "BARO", "Iffc", "TimeMS,Alt,Press,Temp");
    log.rec(132, &[S("ArduPlane V3.1.2beta1 (834f90e8)")]);
    log.rec(3, &[N(10.0), N(500.0)]);
    for k in 0..K {
        let ms = 20_000.0 + k as f64 * 100.0;
        for ty in [131, 135, 149] {
            log.rec(
                ty,
                &[N(ms), N(0.0), N(0.0), N(0.0), N(0.0), N(0.0), N(-9.8)],
            );
        }
        log.rec(1, &[N(ms), N(0.0), N(0.0), N(10.0)]);
        log.rec(136, &[N(ms), N(1.0), N(95_000.0), N(20.0)]);
        if k % 2 == 0 {
            let gps = [
                N(3.0),
                N(379_325_800.0),
                N(1813.0),
                N(9.0),
                N(1.5),
                N(42.85),
                N(-2.68),
                N(0.0),
                N(514.24),
                N(0.13),
                N(12.5),
                N(-0.2),
                N(ms + 2.0),
            ];
            log.rec(130, &gps);
        }
        if k == 20 {
            log.rec(3, &[N(11.0), N(500.0)]);
            log.rec(13, &[N(10.0)]);
        }
    }
    let r = read(&log.bytes).unwrap();
    let c = &r.counts;
    assert_eq!(c.records["imu"], 3 * K as u64);
    assert_eq!(
        c.instances["imu"],
        BTreeMap::from([(0, K as u64), (1, K as u64), (2, K as u64)])
    );
    assert_eq!(
        (c.bad_records, c.rejected_values, c.skipped_bytes),
        (0, 0, 0)
    );
    assert_eq!(r.imu[0].time_us, VehicleUs::from_us(20_000_000));
    assert_eq!(
        r.gnss[0].time_us,
        VehicleUs::from_us(20_002_000),
        "GPS time from T, not the GPS time of week"
    );
    assert_eq!(r.gnss[0].h_acc_m, None);
    assert!((r.baro[0].pressure_hpa - 950.0).abs() < 1e-9);
    assert_eq!(
        r.firmware.as_deref(),
        Some("ArduPlane V3.1.2beta1 (834f90e8)")
    );
    // The first MODE precedes every timed record: it takes the first one's time.
    let modes: Vec<_> = r
        .modes
        .iter()
        .map(|m| (m.time_us, m.custom_mode, m.name.as_str()))
        .collect();
    assert_eq!(
        modes,
        vec![(20_000_000, 10, "AUTO"), (22_000_000, 11, "RTL")]
    );
    assert_eq!(
        r.armed,
        vec![ArmedChange {
            time_us: 22_000_000,
            armed: true
        }]
    );
    assert_eq!(r.origin, None);
}

#[test]
fn synthetic_cut_at_every_offset() {
    let log = modern_log(false);
    let full = read(&log.bytes).unwrap();
    assert!(!full.counts.truncated);
    let mut prev_records = 0;
    for cut in 0..log.bytes.len() {
        let bytes = &log.bytes[..cut];
        let at_boundary = log.starts.binary_search(&cut).is_ok();
        match read(bytes) {
            Ok(r) => {
                assert_eq!(r.counts.truncated, !at_boundary, "cut {cut}");
                assert_eq!(r.counts.skipped_bytes, 0, "cut {cut}");
                let n = r.counts.records["imu"];
                assert!(n >= prev_records && n <= full.counts.records["imu"]);
                prev_records = n;
            }
            Err(e) => assert!(
                matches!(
                    e,
                    DataFlashError::NoImu { .. }
                        | DataFlashError::NoFmt { .. }
                        | DataFlashError::NotDataFlash { .. }
                ),
                "cut {cut}: {e:?}"
            ),
        }
    }
}

/// A tiny xorshift64 generator (deterministic, seeded).
struct XorShift(u64);

impl XorShift {
    fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.0 = x;
        x
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }

    fn byte(&mut self) -> u8 {
        self.next().to_le_bytes()[0]
    }
}

/// Every vocabulary value is finite and every channel is in time order.
fn assert_sane(r: &ImportedLog) {
    assert!(
        r.imu
            .iter()
            .all(|s| s.specific_force_frd_m_s2.iter().all(|v| v.is_finite()))
    );
    assert!(r.imu.windows(2).all(|w| w[0].time_us <= w[1].time_us));
    assert!(
        r.gnss
            .iter()
            .all(|g| g.lat_deg.is_finite() && g.lon_deg.is_finite() && g.alt_msl_m.is_finite())
    );
    assert!(r.gnss.windows(2).all(|w| w[0].time_us <= w[1].time_us));
    assert!(
        r.attitude
            .iter()
            .all(|a| a.yaw_rad > -std::f64::consts::PI - 1e-12
                && a.yaw_rad <= std::f64::consts::PI + 1e-12)
    );
    assert!(r.attitude.windows(2).all(|w| w[0].time_us <= w[1].time_us));
    assert!(
        r.baro
            .iter()
            .all(|b| b.pressure_hpa.is_finite() && b.pressure_hpa > 0.0)
    );
    assert!(r.modes.windows(2).all(|w| w[0].time_us <= w[1].time_us));
    let all_times = r
        .imu
        .iter()
        .map(|s| s.time_us)
        .chain(r.gnss.iter().map(|g| g.time_us));
    assert!(
        all_times.into_iter().all(|t| t > VehicleUs::from_us(0)),
        "never a zero time"
    );
}

#[test]
fn synthetic_mutations_never_panic() {
    let base = modern_log(true).bytes;
    let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
    for _ in 0..1500 {
        let mut b = base.clone();
        match rng.below(4) {
            0 => {
                for _ in 0..1 + rng.below(8) {
                    let i = rng.below(b.len());
                    b[i] ^= rng.byte() | 1;
                }
            }
            1 => {
                let at = rng.below(b.len());
                let junk: Vec<u8> = (0..1 + rng.below(200)).map(|_| rng.byte()).collect();
                b.splice(at..at, junk);
            }
            2 => {
                let at = rng.below(b.len());
                let end = (at + 1 + rng.below(300)).min(b.len());
                b.drain(at..end);
            }
            _ => {
                // headers of random types sprinkled in
                for _ in 0..1 + rng.below(5) {
                    let at = rng.below(b.len());
                    let t = rng.byte();
                    b.splice(at..at, [HEAD1, HEAD2, t]);
                }
            }
        }
        if let Ok(r) = read(&b) {
            assert_sane(&r);
        }
    }
}

#[test]
fn not_dataflash_inputs_say_what_they_are() {
    let seen = |bytes: &[u8]| match read(bytes) {
        Err(DataFlashError::NotDataFlash { seen, head }) => (seen, head),
        other => panic!("{other:?}"),
    };
    assert_eq!(seen(&[]), (Seen::Empty, "none".to_owned()));
    let mut ulog = b"ULog\x01\x12\x35\x01".to_vec();
    ulog.extend([0u8; 200]);
    assert_eq!(
        seen(&ulog),
        (Seen::ULog, "55 4c 6f 67 01 12 35 01".to_owned())
    );
    assert_eq!(seen(b"timestamp,lat,lon\n1,2,3\n").0, Seen::Text);
    let mut rng = XorShift(12345);
    let random: Vec<u8> = (0..65_536).map(|_| rng.byte()).collect();
    assert_eq!(seen(&random).0, Seen::Binary);
    for bytes in [&[][..], &ulog, &random] {
        assert!(!looks_like(bytes));
    }
    let e = read(&[HEAD1, HEAD2, 7, 1, 2, 3]).unwrap_err();
    assert_eq!(e, DataFlashError::NoFmt { len: 6 });
}

#[test]
fn a_log_without_imu_is_refused() {
    let mut log = Log::new();
    log.fmt(ATT, "ATT", "QccC", "TimeUS,Roll,Pitch,Yaw");
    log.rec(ATT, &[N(1e6), N(0.0), N(0.0), N(0.0)]);
    assert_eq!(
        read(&log.bytes).unwrap_err(),
        DataFlashError::NoImu { records: 3 }
    );
}

#[test]
fn formats_that_cannot_be_decoded_are_counted() {
    let mut log = Log::new();
    // An unknown format character: framed by its declared length, counted, dropped.
    log.fmt_raw(IMU, 3 + 8 + 4, "IMU", "QX", "TimeUS,AccX");
    log.bytes.extend([HEAD1, HEAD2, IMU]);
    log.bytes.extend([0u8; 12]);
    // A declared length longer than the fields (ArduPilot 3.4's BAR3): decoded.
    log.fmt_raw(BARO, 3 + 8 + 4 + 4, "BARO", "Qf", "TimeUS,Press");
    log.bytes.extend([HEAD1, HEAD2, BARO]);
    log.bytes.extend(5_000_000u64.to_le_bytes());
    log.bytes.extend(90_000f32.to_le_bytes());
    log.bytes.extend([0u8; 4]);
    let r = read(&log.bytes).unwrap();
    assert_eq!(r.counts.records["imu"], 1);
    assert_eq!(r.counts.bad_records, 1);
    assert_eq!(r.baro.len(), 1);
    assert!((r.baro[0].pressure_hpa - 900.0).abs() < 1e-9);
    assert!(r.imu.is_empty());
}

#[test]
fn field_decoding() {
    assert_eq!(f16_to_f64(0x3C00), 1.0);
    assert_eq!(f16_to_f64(0xC000), -2.0);
    assert_eq!(f16_to_f64(0x0001), 2f64.powi(-24));
    assert_eq!(f16_to_f64(0x7C00), f64::INFINITY);
    assert!(f16_to_f64(0x7E00).is_nan());
    let rec = [0xA3, 0x95, 1, 0x9C, 0xFF, 0x80, 0x96, 0x98, 0x00];
    assert_eq!(
        num(
            &rec,
            Col {
                ty: b'c',
                offset: 3
            }
        ),
        Some(-1.0)
    );
    assert_eq!(
        num(
            &rec,
            Col {
                ty: b'L',
                offset: 5
            }
        ),
        Some(1.0)
    );
    assert_eq!(
        num(
            &rec,
            Col {
                ty: b'L',
                offset: 6
            }
        ),
        None,
        "past the end"
    );
    assert_eq!(
        int(
            &rec,
            Col {
                ty: b'f',
                offset: 3
            }
        ),
        None
    );
    assert!(is_firmware("APM:Copter V3.4.4-rc1 (65ffe9d7)"));
    assert!(!is_firmware("Frame: QUAD"));
    assert_eq!(mode_name(Some("ArduPlane V3.1.2"), 12), "LOITER");
    assert_eq!(mode_name(Some("ArduCopter V3.3-dev"), 16), "POSHOLD");
    assert_eq!(mode_name(None, 3), "");
}

// ---- real logs (../shared/data/reallogs, read in place) ----

fn reallogs() -> Option<Vec<PathBuf>> {
    let base = std::env::var("DRIFTGUARD_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data")));
    let dir = base.join("reallogs");
    let Ok(entries) = std::fs::read_dir(&dir) else {
        eprintln!(
            "dataflash real-log tests: {} absent, skipped",
            dir.display()
        );
        return None;
    };
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("bin")))
        .collect();
    files.sort();
    Some(files)
}

fn name(p: &Path) -> String {
    p.file_name().unwrap().to_string_lossy().into_owned()
}

/// Nominal rate of a channel: 1 / median step.
fn rate_hz(times: impl Iterator<Item = u64>) -> f64 {
    let t: Vec<u64> = times.collect();
    let mut dt: Vec<u64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|&d| d > 0)
        .collect();
    dt.sort_unstable();
    1e6 / dt[dt.len() / 2] as f64
}

#[test]
fn real_logs_read() {
    let Some(files) = reallogs() else { return };
    for path in &files {
        let bytes = std::fs::read(path).unwrap();
        assert!(looks_like(&bytes), "{}", name(path));
        let r = read(&bytes).unwrap_or_else(|e| panic!("{}: {e}", name(path)));
        let c = &r.counts;
        for key in ["imu", "gnss", "attitude"] {
            assert!(c.records[key] > 0, "{} {key}", name(path));
        }
        assert!(!r.imu.is_empty() && !r.gnss.is_empty() && !r.attitude.is_empty());
        assert!(r.firmware.is_some(), "{}", name(path));
        assert_eq!(c.skipped_bytes, 0, "{}", name(path));
        assert_sane(&r);
        let mut z: Vec<f64> = r.imu.iter().map(|s| s.specific_force_frd_m_s2[2]).collect();
        z.sort_by(f64::total_cmp);
        let median_z = z[z.len() / 2];
        // ≈ −g; the vibrating 8-10-2014_11 flight has a median of −7.7 m/s²
        // (pymavlink reads the same).
        assert!(
            (-12.0..-7.0).contains(&median_z),
            "{}: median AccZ {median_z}",
            name(path)
        );
        let fix = r.gnss.iter().find(|g| g.fix_type.is_3d()).unwrap();
        assert!(
            fix.lat_deg.abs() > 1.0 && fix.lat_deg.abs() < 60.0,
            "{}",
            name(path)
        );
    }
}

#[test]
fn real_logs_known_facts() {
    let Some(files) = reallogs() else { return };
    for path in &files {
        let n = name(path);
        let expected_hz = if n.starts_with("erle_pxf_copter") {
            50.0
        } else if n.starts_with("erle_pxf_plane") {
            10.0
        } else if n.starts_with("log_0036") || n.starts_with("TA2024") || n.starts_with("DeLorean")
        {
            25.0
        } else {
            continue;
        };
        let r = read(&std::fs::read(path).unwrap()).unwrap();
        let hz = rate_hz(r.imu.iter().map(|s| s.time_us.as_us()));
        assert!(
            (hz / expected_hz - 1.0).abs() < 0.1,
            "{n}: IMU {hz:.1} Hz, expected {expected_hz}"
        );
        let c = &r.counts;
        if n.starts_with("erle_pxf_plane") {
            assert!(
                r.baro.is_empty() && c.records["baro"] == 0,
                "{n}: the plane log has no BARO"
            );
            assert!(r.firmware.as_deref().unwrap().starts_with("ArduPlane"));
            let plane_names = [
                "MANUAL",
                "CIRCLE",
                "STABILIZE",
                "FLY_BY_WIRE_A",
                "FLY_BY_WIRE_B",
                "AUTO",
                "RTL",
                "LOITER",
                "GUIDED",
                "TRAINING",
                "ACRO",
                "CRUISE",
            ];
            assert!(
                !r.modes.is_empty()
                    && r.modes
                        .iter()
                        .all(|m| plane_names.contains(&m.name.as_str())),
                "{n}: {:?}",
                r.modes
            );
        } else {
            assert!(!r.baro.is_empty(), "{n}");
        }
        if n.starts_with("log_0036") {
            let imu = &c.instances["imu"];
            assert_eq!(imu.len(), 2, "{n}: IMU and IMU2");
            assert_eq!(imu[&0], imu[&1]);
            assert_eq!(r.imu.len() as u64, imu[&0]);
        }
        if n.starts_with("DeLorean") {
            assert_eq!(
                c.instances["imu"].keys().copied().collect::<Vec<_>>(),
                vec![0, 1]
            );
            assert_eq!(
                c.instances["baro"].keys().copied().collect::<Vec<_>>(),
                vec![0, 1]
            );
            let o = r.origin.unwrap();
            assert!((o.lat_deg + 35.363).abs() < 0.01 && (o.lon_deg - 149.165).abs() < 0.01);
            assert!(r.gnss.iter().all(|g| g.h_acc_m.is_some()));
            assert!(!r.armed.is_empty());
        }
        if n.starts_with("erle") {
            assert!(r.gnss.iter().all(|g| g.h_acc_m.is_none()), "{n}: no GPA");
            assert_eq!(r.origin, None);
        }
        if n.starts_with("erle_pxf_copter_10-11-2014_104") {
            let names: Vec<&str> = r.modes.iter().map(|m| m.name.as_str()).collect();
            assert!(
                names.contains(&"ALT_HOLD") && names.contains(&"LOITER") && names.contains(&"RTL"),
                "{names:?}"
            );
        }
    }
}

#[test]
fn real_logs_global_position() {
    let Some(files) = reallogs() else { return };
    for path in &files {
        let n = name(path);
        let r = read(&std::fs::read(path).unwrap()).unwrap();
        if n.starts_with("erle") {
            // ArduPilot 3.2 (2014): no POS record.
            assert!(
                r.global.is_empty() && r.counts.records["global"] == 0,
                "{n}"
            );
            continue;
        }
        let (moving, headed) = crate::logs::assert_global_near_first_fix(&r, 1_000.0, &n);
        assert_eq!(r.counts.records["global"], r.global.len() as u64, "{n}");
        assert!(moving > 0 && headed == r.global.len(), "{n}");
    }
}

/// The smallest few real logs (test time).
fn small_logs(files: &[PathBuf], n: usize) -> Vec<PathBuf> {
    let mut by_size: Vec<(u64, PathBuf)> = files
        .iter()
        .map(|p| (std::fs::metadata(p).unwrap().len(), p.clone()))
        .collect();
    by_size.sort();
    by_size.into_iter().take(n).map(|(_, p)| p).collect()
}

#[test]
fn real_logs_cut_mid_record() {
    let Some(files) = reallogs() else { return };
    for path in small_logs(&files, 3) {
        let bytes = std::fs::read(&path).unwrap();
        let full = read(&bytes).unwrap();
        for frac in [0.3, 0.6, 0.9] {
            let from = (bytes.len() as f64 * frac) as usize;
            let h = from
                + bytes[from..]
                    .windows(2)
                    .position(|w| w == [HEAD1, HEAD2])
                    .unwrap();
            for extra in [1, 2, 3, 7] {
                let r = read(&bytes[..h + extra]).unwrap();
                assert!(r.counts.truncated, "{} cut at {}", name(&path), h + extra);
                assert!(r.counts.records["imu"] < full.counts.records["imu"]);
                assert!(r.imu.len() < full.imu.len());
                assert_sane(&r);
            }
        }
    }
}

#[test]
fn real_logs_corrupted() {
    let Some(files) = reallogs() else { return };
    for (k, path) in small_logs(&files, 2).into_iter().enumerate() {
        let bytes = std::fs::read(&path).unwrap();
        let full = read(&bytes).unwrap();
        for seed in [1u64, 2, 3] {
            let mut rng = XorShift(0xD1B5_4A32_D192_ED03 ^ (seed << 8) ^ k as u64);
            let mut b = bytes.clone();
            for _ in 0..300 {
                let i = rng.below(b.len());
                b[i] ^= rng.byte() | 1;
            }
            let at = rng.below(b.len());
            let junk: Vec<u8> = (0..500).map(|_| rng.byte()).collect();
            b.splice(at..at, junk);
            match read(&b) {
                Ok(r) => {
                    assert!(r.counts.skipped_bytes > 0, "{} seed {seed}", name(&path));
                    assert!(r.imu.len() as f64 > 0.8 * full.imu.len() as f64);
                    assert_sane(&r);
                }
                Err(e) => assert!(matches!(
                    e,
                    DataFlashError::NoImu { .. } | DataFlashError::NoFmt { .. }
                )),
            }
        }
    }
}
