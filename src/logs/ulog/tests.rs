use super::*;
use crate::time::VehicleUs;
use std::f64::consts::{FRAC_PI_2, PI};
use std::path::PathBuf;

// ---------------------------------------------------------------------------
// A small ULog encoder for synthetic logs.

/// Bytes of a ULog file under construction, with where each message starts and ends.
struct Enc {
    buf: Vec<u8>,
    messages: Vec<(usize, usize)>,
}

impl Enc {
    fn new() -> Self {
        let mut buf = MAGIC.to_vec();
        buf.push(1);
        buf.extend_from_slice(&1_000u64.to_le_bytes());
        Self {
            buf,
            messages: Vec::new(),
        }
    }

    fn len(&self) -> usize {
        self.buf.len()
    }

    fn message_bytes(typ: u8, payload: &[u8]) -> Vec<u8> {
        let mut m = u16::try_from(payload.len()).unwrap().to_le_bytes().to_vec();
        m.push(typ);
        m.extend_from_slice(payload);
        m
    }

    fn msg(&mut self, typ: u8, payload: &[u8]) -> &mut Self {
        let start = self.buf.len();
        self.buf.extend(Self::message_bytes(typ, payload));
        self.messages.push((start, self.buf.len()));
        self
    }

    fn raw(&mut self, bytes: &[u8]) -> &mut Self {
        self.buf.extend_from_slice(bytes);
        self
    }

    fn flag_bits(&mut self, incompat: [u8; 8]) -> &mut Self {
        let mut p = vec![0u8; 8];
        p.extend_from_slice(&incompat);
        p.extend_from_slice(&[0u8; 24]);
        self.msg(b'B', &p)
    }

    /// Sets `appended_offsets[i]` of the flag bits at offset 16.
    fn set_appended_offset(&mut self, i: usize, offset: usize) {
        let at = FILE_HEADER_LEN + MSG_HEADER_LEN + 16 + 8 * i;
        self.buf[at..at + 8].copy_from_slice(&u64::try_from(offset).unwrap().to_le_bytes());
    }

    fn format(&mut self, text: &str) -> &mut Self {
        self.msg(b'F', text.as_bytes())
    }

    fn key_value(key: &str, value: &[u8]) -> Vec<u8> {
        let mut p = vec![u8::try_from(key.len()).unwrap()];
        p.extend_from_slice(key.as_bytes());
        p.extend_from_slice(value);
        p
    }

    fn info_str(&mut self, name: &str, value: &str) -> &mut Self {
        let key = format!("char[{}] {name}", value.len());
        self.msg(b'I', &Self::key_value(&key, value.as_bytes()))
    }

    fn info_u32(&mut self, name: &str, value: u32) -> &mut Self {
        let key = format!("uint32_t {name}");
        self.msg(b'I', &Self::key_value(&key, &value.to_le_bytes()))
    }

    fn param_i32(&mut self, name: &str, value: i32) -> &mut Self {
        let key = format!("int32_t {name}");
        self.msg(b'P', &Self::key_value(&key, &value.to_le_bytes()))
    }

    fn add(&mut self, multi_id: u8, msg_id: u16, name: &str) -> &mut Self {
        let mut p = vec![multi_id];
        p.extend_from_slice(&msg_id.to_le_bytes());
        p.extend_from_slice(name.as_bytes());
        self.msg(b'A', &p)
    }

    fn data_bytes(msg_id: u16, body: &[u8]) -> Vec<u8> {
        let mut p = msg_id.to_le_bytes().to_vec();
        p.extend_from_slice(body);
        Self::message_bytes(b'D', &p)
    }

    fn data(&mut self, msg_id: u16, body: &[u8]) -> &mut Self {
        let mut p = msg_id.to_le_bytes().to_vec();
        p.extend_from_slice(body);
        self.msg(b'D', &p)
    }

    fn dropout(&mut self, ms: u16) -> &mut Self {
        self.msg(b'O', &ms.to_le_bytes())
    }

    fn sync(&mut self) -> &mut Self {
        self.msg(b'S', &SYNC_MAGIC)
    }

    fn log(&mut self, time_us: u64, text: &str) -> &mut Self {
        let mut p = vec![b'6'];
        p.extend_from_slice(&time_us.to_le_bytes());
        p.extend_from_slice(text.as_bytes());
        self.msg(b'L', &p)
    }
}

/// Little-endian topic bytes.
#[derive(Default)]
struct Body(Vec<u8>);

impl Body {
    fn u64(mut self, v: u64) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn i32(mut self, v: i32) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn f32(mut self, v: f32) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn f64(mut self, v: f64) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u8(mut self, v: u8) -> Self {
        self.0.push(v);
        self
    }
}

const IMU0: u16 = 0;
const IMU1: u16 = 1;
const GPS: u16 = 2;
const ATT: u16 = 3;
const AIR: u16 = 4;
const STATUS: u16 = 5;
const LPOS: u16 = 6;
const SENSOR_GPS: u16 = 7;

/// Formats in the shape of PX4's: a nested type ahead of the accelerometer (its size
/// places the fields after it), trailing padding that the data omits.
const FORMATS: &[&str] = &[
    "vec3:float x;float y;float z;",
    "sensor_combined:uint64_t timestamp;vec3 gyro_rad;int32_t accelerometer_timestamp_relative;\
     float[3] accelerometer_m_s2;uint8_t[4] _padding0;",
    "vehicle_gps_position:uint64_t timestamp;int32_t lat;int32_t lon;int32_t alt;float eph;\
     float epv;float hdop;float vel_m_s;float cog_rad;uint8_t fix_type;uint8_t satellites_used;\
     uint8_t[2] _padding0;",
    "sensor_gps:uint64_t timestamp;double latitude_deg;double longitude_deg;double altitude_msl_m;\
     double altitude_ellipsoid_m;float eph;float epv;float s_variance_m_s;uint8_t fix_type;\
     uint8_t satellites_used;uint8_t[2] _padding0;",
    "vehicle_attitude:uint64_t timestamp;float[4] q;",
    "vehicle_air_data:uint64_t timestamp;float baro_pressure_pa;uint8_t[4] _padding0;",
    "vehicle_status:uint64_t timestamp;uint8_t nav_state;uint8_t arming_state;uint8_t[6] _padding0;",
    "vehicle_local_position:uint64_t timestamp;double ref_lat;double ref_lon;float ref_alt;\
     bool xy_global;uint8_t[3] _padding0;",
];

/// Definitions and subscriptions; `incompat` for the flag bits.
fn base(incompat: [u8; 8]) -> Enc {
    let mut e = Enc::new();
    e.flag_bits(incompat);
    for f in FORMATS {
        e.format(&f.split_whitespace().collect::<Vec<_>>().join(" "));
    }
    e.info_str("sys_name", "PX4")
        .info_str("ver_sw", "0123abcd")
        .info_u32("ver_sw_release", 0x010e_03ff)
        .param_i32("SYS_AUTOSTART", 4001)
        .add(0, IMU0, "sensor_combined")
        .add(1, IMU1, "sensor_combined")
        .add(0, GPS, "vehicle_gps_position")
        .add(0, ATT, "vehicle_attitude")
        .add(0, AIR, "vehicle_air_data")
        .add(0, STATUS, "vehicle_status")
        .add(0, LPOS, "vehicle_local_position");
    e
}

fn imu(t: u64, accel: [f32; 3]) -> Vec<u8> {
    let b = Body::default().u64(t).f32(0.01).f32(0.02).f32(0.03).i32(0);
    b.f32(accel[0]).f32(accel[1]).f32(accel[2]).0
}

fn gps_old(t: u64, lat_e7: i32, lon_e7: i32, alt_mm: i32, fix: u8) -> Vec<u8> {
    let b = Body::default().u64(t).i32(lat_e7).i32(lon_e7).i32(alt_mm);
    let b = b.f32(0.8).f32(1.2).f32(0.0).f32(3.0).f32(-FRAC_PI_2 as f32);
    b.u8(fix).u8(12).0
}

fn gps_new(t: u64, lat: f64, lon: f64, alt: f64, fix: u8) -> Vec<u8> {
    let b = Body::default()
        .u64(t)
        .f64(lat)
        .f64(lon)
        .f64(alt)
        .f64(alt + 48.0);
    b.f32(0.5).f32(0.9).f32(0.2).u8(fix).u8(9).0
}

fn att(t: u64, q: [f32; 4]) -> Vec<u8> {
    Body::default()
        .u64(t)
        .f32(q[0])
        .f32(q[1])
        .f32(q[2])
        .f32(q[3])
        .0
}

fn air(t: u64, pa: f32) -> Vec<u8> {
    Body::default().u64(t).f32(pa).0
}

fn status(t: u64, nav: u8, arming: u8) -> Vec<u8> {
    Body::default().u64(t).u8(nav).u8(arming).0
}

fn lpos(t: u64, lat: f64, lon: f64, alt: f32, xy_global: bool) -> Vec<u8> {
    let b = Body::default().u64(t).f64(lat).f64(lon).f32(alt);
    b.u8(u8::from(xy_global)).0
}

const REST: [f32; 3] = [0.1, -0.2, -9.81];
const OTHER_IMU: [f32; 3] = [0.0, 0.0, -1.0];

/// A log with two sensor_combined instances, every channel, a dropout, a logged
/// string and a sync; then a message cut in half and appended data after it.
/// Returns the log, where the cut message starts and where the appended data starts.
fn synthetic() -> (Enc, usize, usize) {
    let mut e = base([INCOMPAT0_DATA_APPENDED, 0, 0, 0, 0, 0, 0, 0]);
    for i in 0..10 {
        e.data(IMU0, &imu(1_000 + 4_000 * i, REST));
    }
    for i in 0..7 {
        e.data(IMU1, &imu(1_500 + 4_000 * i, OTHER_IMU));
    }
    for i in 0..3 {
        e.data(
            GPS,
            &gps_old(2_000 + 100_000 * i, 473_977_418, 85_455_939, 488_000, 3),
        );
    }
    e.dropout(50).log(1_234, "hello");
    e.sync();
    for i in 0..3 {
        e.data(ATT, &att(3_000 + 10_000 * i, [1.0, 0.0, 0.0, 0.0]));
        e.data(AIR, &air(3_500 + 10_000 * i, 95_600.0));
    }
    e.data(STATUS, &status(4_000, 4, 1))
        .data(STATUS, &status(5_000, 4, 2))
        .data(STATUS, &status(6_000, 17, 2));
    e.data(LPOS, &lpos(7_000, 0.0, 0.0, 0.0, false))
        .data(LPOS, &lpos(8_000, 47.0, 8.0, 400.0, true));
    let cut_start = e.len();
    let whole = Enc::data_bytes(IMU0, &imu(45_000, REST));
    e.raw(&whole[..whole.len() / 2]);
    let appended = e.len();
    e.set_appended_offset(0, appended);
    e.data(IMU0, &imu(50_000, REST))
        .data(IMU0, &imu(54_000, REST))
        .data(IMU1, &imu(50_500, OTHER_IMU));
    (e, cut_start, appended)
}

fn record(log: &ImportedLog, key: &str) -> u64 {
    log.counts.records.get(key).copied().unwrap_or(0)
}

fn damage(c: &ImportCounts) -> u64 {
    c.skipped_bytes + c.unknown_type + c.bad_records + c.rejected_values
}

#[test]
fn synthetic_log_two_instances_appended_data_and_dropout() {
    let (e, cut_start, appended) = synthetic();
    let log = read(&e.buf).unwrap();
    let c = &log.counts;
    assert_eq!(record(&log, "imu"), 20);
    assert_eq!(c.instances["imu"], BTreeMap::from([(0, 12), (1, 8)]));
    // Only the primary instance reaches the vocabulary, appended samples included.
    assert_eq!(log.imu.len(), 12);
    assert!(
        log.imu
            .iter()
            .all(|r| r.specific_force_frd_m_s2[2] == f64::from(REST[2]))
    );
    assert!(log.imu.iter().all(|r| r.source == ImuSource::FlightLog));
    assert_eq!(log.imu.last().unwrap().time_us, VehicleUs::from_us(54_000));
    assert!(log.imu.windows(2).all(|w| w[0].time_us <= w[1].time_us));
    // The message cut by the appended data is dropped, its bytes counted.
    assert_eq!(
        c.skipped_bytes,
        u64::try_from(appended - cut_start).unwrap()
    );
    assert!(!c.truncated);
    assert_eq!(
        (c.bad_records, c.unknown_type, c.rejected_values),
        (0, 0, 0)
    );
    assert_eq!(
        (record(&log, "dropout"), record(&log, "dropout_ms")),
        (1, 50)
    );
    assert_eq!(record(&log, "logged_string"), 1);

    assert_eq!(record(&log, "gnss"), 3);
    let fix = log.gnss[0];
    assert_eq!(fix.fix_type, FixType::Fix3d);
    assert!((fix.lat_deg - 47.397_741_8).abs() < 1e-9);
    assert!((fix.lon_deg - 8.545_593_9).abs() < 1e-9);
    assert!((fix.alt_msl_m - 488.0).abs() < 1e-9);
    assert_eq!(fix.hdop, None, "PX4's unset DOP (0) is None, not a zero");
    assert!((fix.h_acc_m.unwrap() - 0.8).abs() < 1e-6);
    assert!((fix.v_acc_m.unwrap() - 1.2).abs() < 1e-6);
    assert!((fix.ground_speed_m_s.unwrap() - 3.0).abs() < 1e-6);
    assert!(
        (fix.course_deg.unwrap() - 270.0).abs() < 1e-4,
        "−π/2 is west"
    );
    assert_eq!(fix.satellites_visible, Some(12));

    assert_eq!((log.attitude.len(), log.baro.len()), (3, 3));
    assert!((log.baro[0].pressure_hpa - 956.0).abs() < 1e-9);
    let names: Vec<&str> = log.modes.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, ["AUTO_LOITER", "AUTO_TAKEOFF"]);
    assert_eq!(
        (log.modes[1].time_us, log.modes[1].custom_mode),
        (6_000, 17)
    );
    let armed: Vec<(u64, bool)> = log.armed.iter().map(|a| (a.time_us, a.armed)).collect();
    assert_eq!(armed, [(4_000, false), (5_000, true)]);
    let origin = log.origin.unwrap();
    assert_eq!(
        (origin.time_us, origin.lat_deg, origin.lon_deg),
        (8_000, 47.0, 8.0)
    );
    assert_eq!(log.firmware.as_deref(), Some("PX4 v1.14.3 (git 0123abcd)"));
    assert_eq!(
        (log.format, log.autopilot),
        (LogFormat::ULog, Autopilot::Px4)
    );
}

#[test]
fn synthetic_log_cut_at_every_offset() {
    let (e, cut_start, _) = synthetic();
    for cut in FILE_HEADER_LEN..=e.len() {
        let log = read(&e.buf[..cut]).unwrap();
        if cut < cut_start {
            let inside = e.messages.iter().any(|&(s, end)| s < cut && cut < end);
            assert_eq!(log.counts.truncated, inside, "cut at {cut}");
            assert_eq!(
                log.counts.bad_records + log.counts.unknown_type,
                0,
                "cut at {cut}"
            );
        }
    }
}

#[test]
fn unknown_incompatible_bits_are_refused_by_name() {
    let e = base([0b11, 0, 0, 0x80, 0, 0, 0, 0]);
    let err = read(&e.buf).unwrap_err();
    let expected = vec![FlagBit { byte: 0, bit: 1 }, FlagBit { byte: 3, bit: 7 }];
    assert_eq!(err, ULogError::IncompatibleFlags { unknown: expected });
    // The known bit alone (appended data) is fine, with no offset set.
    assert!(read(&base([1, 0, 0, 0, 0, 0, 0, 0]).buf).is_ok());
}

#[test]
fn inputs_that_are_not_ulog_are_named() {
    assert_eq!(read(&[]).unwrap_err(), ULogError::Empty);
    let dataflash = [0xA3, 0x95, 0x80, 0x80, 0x59, 0x46, 0x4d, 0x54, 0x00];
    assert_eq!(read(&dataflash).unwrap_err(), ULogError::DataFlash);
    let garbage: Vec<u8> = (0u8..64).collect();
    assert_eq!(
        read(&garbage).unwrap_err(),
        ULogError::NotULog {
            first_bytes: "00 01 02 03 04 05 06 07".to_owned()
        }
    );
    assert_eq!(
        read(&MAGIC[..5]).unwrap_err(),
        ULogError::TooShort { len: 5 }
    );
    let e = base([0; 8]);
    assert_eq!(
        read(&e.buf[..12]).unwrap_err(),
        ULogError::TooShort { len: 12 }
    );
    assert!(looks_like(&e.buf));
    assert!(!looks_like(&e.buf[..12]) && !looks_like(&dataflash) && !looks_like(&garbage));
    // A bare header is a readable, empty log.
    let log = read(&e.buf[..FILE_HEADER_LEN]).unwrap();
    assert!(log.imu.is_empty() && !log.counts.truncated);
}

#[test]
fn unknown_message_type_and_msg_id_are_skipped_and_counted() {
    let mut e = base([0; 8]);
    e.data(IMU0, &imu(1_000, REST));
    e.msg(b'X', b"a message type from a future ULog");
    e.data(IMU0, &imu(2_000, REST));
    e.data(42, &imu(2_500, REST));
    e.data(IMU0, &imu(3_000, REST));
    let log = read(&e.buf).unwrap();
    assert_eq!(log.imu.len(), 3);
    assert_eq!(log.counts.unknown_type, 2);
    assert_eq!((log.counts.skipped_bytes, log.counts.bad_records), (0, 0));
}

#[test]
fn garbage_is_skipped_by_resyncing_on_the_sync_magic() {
    let mut e = base([0; 8]);
    e.data(IMU0, &imu(1_000, REST));
    e.raw(&[0xEE; 57]);
    e.sync();
    e.data(IMU0, &imu(2_000, REST));
    let log = read(&e.buf).unwrap();
    assert_eq!(log.imu.len(), 2);
    assert!(log.counts.bad_records + log.counts.unknown_type >= 1);
    // The garbage; the sync message is read as a message.
    assert_eq!(log.counts.skipped_bytes, 57);
}

#[test]
fn garbage_is_skipped_by_resyncing_on_chained_headers_without_sync() {
    let mut e = base([0; 8]);
    e.data(IMU0, &imu(1_000, REST));
    let mut rng = XorShift(7);
    let garbage: Vec<u8> = (0..300).map(|_| rng.next().to_le_bytes()[0]).collect();
    e.raw(&garbage);
    for i in 0..5 {
        e.data(IMU0, &imu(2_000 + 1_000 * i, REST));
    }
    let log = read(&e.buf).unwrap();
    assert!(log.imu.len() >= 5, "{} samples", log.imu.len());
    assert!(log.counts.skipped_bytes >= 250, "{:?}", log.counts);
    // A data message whose size does not match its format is bad, not believed.
    let mut e = base([0; 8]);
    let mut short = imu(1_000, REST);
    short.truncate(20);
    e.data(IMU0, &short).data(IMU0, &imu(2_000, REST));
    let log = read(&e.buf).unwrap();
    assert_eq!((log.imu.len(), log.counts.bad_records), (1, 1));
    assert_eq!(record(&log, "imu"), 1);
}

#[test]
fn bad_values_are_counted_and_their_samples_skipped() {
    let mut e = base([0; 8]);
    e.data(IMU0, &imu(1_000, REST))
        .data(IMU0, &imu(2_000, [f32::NAN, 0.0, -9.8]))
        .data(IMU0, &imu(3_000, [0.0, f32::INFINITY, -9.8]))
        .data(IMU0, &imu(4_000, [0.0, 0.0, -5_000.0]))
        .data(IMU0, &imu(0, REST))
        .data(IMU1, &imu(5_000, [f32::NAN; 3]));
    e.data(GPS, &gps_old(1_000, 950_000_000, 0, 0, 3))
        .data(GPS, &gps_old(2_000, 10, 10, 10, 99));
    e.data(ATT, &att(1_000, [2.0, 0.0, 0.0, 0.0]))
        .data(ATT, &att(2_000, [f32::NAN, 0.0, 0.0, 0.0]));
    e.data(AIR, &air(1_000, f32::NAN))
        .data(AIR, &air(2_000, 0.0));
    let log = read(&e.buf).unwrap();
    // Counted as records (as pyulog counts them), rejected before the vocabulary.
    assert_eq!(record(&log, "imu"), 6);
    assert_eq!(log.imu.len(), 1);
    assert_eq!(record(&log, "gnss"), 2);
    assert!(log.gnss.is_empty() && log.attitude.is_empty() && log.baro.is_empty());
    // The non-primary instance is counted, never decoded.
    assert_eq!(log.counts.rejected_values, 4 + 2 + 2 + 2);
}

#[test]
fn sensor_gps_is_read_alone_and_vehicle_gps_position_preferred() {
    let mut e = base([0; 8]);
    e.add(0, SENSOR_GPS, "sensor_gps");
    e.data(SENSOR_GPS, &gps_new(1_000, 47.5, 8.5, 500.0, 6));
    let log = read(&e.buf).unwrap();
    assert_eq!(record(&log, "gnss"), 1);
    let fix = log.gnss[0];
    assert_eq!(
        (fix.lat_deg, fix.lon_deg, fix.alt_msl_m),
        (47.5, 8.5, 500.0)
    );
    assert_eq!(fix.alt_ellipsoid_m, Some(548.0));
    assert_eq!(fix.fix_type, FixType::RtkFixed);
    assert!((fix.vel_acc_m_s.unwrap() - 0.2).abs() < 1e-6);
    assert_eq!(fix.ground_speed_m_s, None);

    e.data(GPS, &gps_old(2_000, 100_000_000, 200_000_000, 0, 2));
    let log = read(&e.buf).unwrap();
    assert_eq!((record(&log, "gnss"), record(&log, "sensor_gps")), (1, 1));
    assert_eq!(log.gnss[0].fix_type, FixType::Fix2d);
    assert!((log.gnss[0].lat_deg - 10.0).abs() < 1e-12);
}

#[test]
fn multi_info_defaults_tagged_strings_and_remove_are_read() {
    let mut e = base([0; 8]);
    let multi = Enc::key_value("char[5] perf_top", b"cpu 1");
    let mut m = vec![0u8];
    m.extend_from_slice(&multi);
    e.msg(b'M', &m);
    m[0] = 1;
    e.msg(b'M', &m);
    let mut q = vec![0b11u8];
    q.extend_from_slice(&Enc::key_value(
        "float MPC_XY_VEL_MAX",
        &12f32.to_le_bytes(),
    ));
    e.msg(b'Q', &q);
    let mut c = vec![b'4'];
    c.extend_from_slice(&7u16.to_le_bytes());
    c.extend_from_slice(&9_000u64.to_le_bytes());
    c.extend_from_slice(b"tagged");
    e.msg(b'C', &c);
    e.data(IMU0, &imu(1_000, REST));
    e.msg(b'R', &IMU0.to_le_bytes());
    e.data(IMU0, &imu(2_000, REST));
    e.param_i32("SYS_AUTOSTART", 4002);
    e.data(GPS, &gps_old(3_000, 1, 1, 1, 3));
    let log = read(&e.buf).unwrap();
    // After the remove, the topic's data is bad (its subscription is gone).
    assert_eq!(log.imu.len(), 1);
    assert_eq!(log.counts.bad_records, 1);
    assert_eq!((log.counts.unknown_type, log.counts.skipped_bytes), (0, 0));
    assert_eq!((record(&log, "logged_string"), log.gnss.len()), (1, 1));
}

#[test]
fn appended_offsets_that_make_no_sense_are_counted_and_ignored() {
    let mut e = base([INCOMPAT0_DATA_APPENDED, 0, 0, 0, 0, 0, 0, 0]);
    e.data(IMU0, &imu(1_000, REST));
    // Inside the flag bits themselves.
    e.set_appended_offset(0, 20);
    let log = read(&e.buf).unwrap();
    assert_eq!((log.imu.len(), log.counts.bad_records), (1, 1));
    // Past the end of a cut copy: nothing appended to read.
    e.set_appended_offset(0, e.len() + 100);
    let log = read(&e.buf).unwrap();
    assert_eq!((log.imu.len(), damage(&log.counts)), (1, 0));
}

#[test]
fn records_out_of_time_order_are_sorted_and_counted() {
    let mut e = base([0; 8]);
    for t in [1_000, 3_000, 2_000, 4_000] {
        e.data(IMU0, &imu(t, REST));
    }
    let log = read(&e.buf).unwrap();
    let times: Vec<u64> = log.imu.iter().map(|r| r.time_us.as_us()).collect();
    assert_eq!(times, [1_000, 2_000, 3_000, 4_000]);
    assert_eq!(record(&log, "time_backwards"), 1);
}

#[test]
fn relative_accelerometer_time_and_narrow_timestamps() {
    let mut e = Enc::new();
    e.format("sensor_combined:uint32_t timestamp;int32_t accelerometer_timestamp_relative;float[3] accelerometer_m_s2;");
    e.add(0, 0, "sensor_combined");
    let sample = |t: u32, rel: i32| {
        let b = Body::default()
            .i32(i32::from_le_bytes(t.to_le_bytes()))
            .i32(rel);
        b.f32(0.0).f32(0.0).f32(-9.8).0
    };
    e.data(0, &sample(u32::MAX - 999, -500))
        .data(0, &sample(1_000, 0))
        .data(0, &sample(2_000, i32::MAX));
    let log = read(&e.buf).unwrap();
    let times: Vec<u64> = log.imu.iter().map(|r| r.time_us.as_us()).collect();
    // The u32 stamp wraps; the first sample is 500 µs before its stamp; the third's
    // relative time is PX4's RELATIVE_TIMESTAMP_INVALID: its values are invalid.
    assert_eq!(times, [u64::from(u32::MAX) - 1_499, (1u64 << 32) + 1_000]);
    assert_eq!(log.counts.rejected_values, 1);
}

#[test]
fn formats_with_nesting_padding_and_cycles() {
    let mut r = Reader::new(&[]);
    for f in [
        "inner:uint16_t a;uint8_t[3] _padding0;",
        "outer:uint64_t timestamp;inner[2] pair;float x;uint8_t[4] _padding0;",
        "loop_a:loop_b b;",
        "loop_b:loop_a a;",
        "uses_loop:uint64_t timestamp;loop_a l;",
    ] {
        r.on_format(f.as_bytes()).unwrap();
    }
    let l = r.layout("outer").unwrap();
    assert_eq!(
        (l.size_min, l.size_full),
        (8 + 2 * 5 + 4, 8 + 2 * 5 + 4 + 4)
    );
    assert_eq!(l.get("x").map(|f| f.offset), Some(18));
    assert_eq!(
        l.get("pair"),
        None,
        "a nested field is not read as a number"
    );
    assert!(r.layout("uses_loop").is_none());
    assert!(r.layout("undefined").is_none());
    assert!(parse_format("no_colon").is_none());
    assert!(parse_format("x:float[0] a;").is_none());
    assert!(parse_format("x:float[99999999] a;").is_none());
}

// ---------------------------------------------------------------------------
// Attitude

/// The Hamilton quaternion of roll, pitch, yaw (Tait-Bryan 3-2-1).
fn quaternion_from_euler(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// v rotated by the unit quaternion q (v' = q v q*).
fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q;
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let u = [x, y, z];
    let t = cross(u, v).map(|c| 2.0 * c);
    let ut = cross(u, t);
    [0, 1, 2].map(|i| v[i] + w * t[i] + ut[i])
}

fn angle_diff(a: f64, b: f64) -> f64 {
    (a - b + PI).rem_euclid(2.0 * PI) - PI
}

#[test]
fn euler_angles_of_known_rotations() {
    let (r, p, y) = euler_321_from_quaternion(1.0, 0.0, 0.0, 0.0);
    assert!(r.abs() < 1e-12 && p.abs() < 1e-12 && y.abs() < 1e-12);
    // Yaw +90°: the nose (body x, forward) points east (NED y): clockwise from north.
    let q = quaternion_from_euler(0.0, 0.0, FRAC_PI_2);
    let nose = rotate(q, [1.0, 0.0, 0.0]);
    assert!((nose[1] - 1.0).abs() < 1e-12);
    let (_, _, yaw) = euler_321_from_quaternion(q[0], q[1], q[2], q[3]);
    assert!((yaw - FRAC_PI_2).abs() < 1e-12);
    // Pitch +30°: the nose goes up (NED z negative).
    let q = quaternion_from_euler(0.0, 30f64.to_radians(), 0.0);
    assert!(rotate(q, [1.0, 0.0, 0.0])[2] < -0.49);
    // Roll +20°: the right wing (body y) goes down (NED z positive).
    let q = quaternion_from_euler(20f64.to_radians(), 0.0, 0.0);
    assert!(rotate(q, [0.0, 1.0, 0.0])[2] > 0.34);
    let (roll, _, _) = euler_321_from_quaternion(q[0], q[1], q[2], q[3]);
    assert!((roll - 20f64.to_radians()).abs() < 1e-12);
}

#[test]
fn euler_angles_round_trip_and_gimbal_lock() {
    for roll_deg in (-175..=175).step_by(35) {
        for pitch_deg in (-85..=85).step_by(17) {
            for yaw_deg in (-180..=180).step_by(30) {
                let want = [roll_deg, pitch_deg, yaw_deg].map(|d| f64::from(d).to_radians());
                let q = quaternion_from_euler(want[0], want[1], want[2]);
                let (r, p, y) = euler_321_from_quaternion(q[0], q[1], q[2], q[3]);
                for (got, want) in [r, p, y].into_iter().zip(want) {
                    assert!(angle_diff(got, want).abs() < 1e-9, "{want} vs {got}");
                }
                // −q is the same rotation.
                let (r2, p2, y2) = euler_321_from_quaternion(-q[0], -q[1], -q[2], -q[3]);
                assert!(angle_diff(r, r2).abs() + (p - p2).abs() + angle_diff(y, y2).abs() < 1e-9);
            }
        }
    }
    // Pitch ±90°: roll and yaw are one degree of freedom; the angles returned
    // must still give the same rotation.
    for pitch in [FRAC_PI_2, -FRAC_PI_2] {
        let q = quaternion_from_euler(0.4, pitch, 1.1);
        let (r, p, y) = euler_321_from_quaternion(q[0], q[1], q[2], q[3]);
        assert_eq!(r, 0.0);
        let back = quaternion_from_euler(r, p, y);
        for v in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] {
            let (a, b) = (rotate(q, v), rotate(back, v));
            assert!((0..3).all(|i| (a[i] - b[i]).abs() < 1e-6), "{a:?} vs {b:?}");
        }
    }
}

// ---------------------------------------------------------------------------
// Real logs (../shared/data/reallogs, or $DRIFTGUARD_DATA/reallogs)

const SITL_LOG: &str = "6ba1abc7-b433-4029-b8f5-3b2bb12d3b6c.ulg";
const EVENTS_LOG: &str = "sample_px4_events.ulg";

fn real_log(name: &str) -> Option<Vec<u8>> {
    let dir = std::env::var("DRIFTGUARD_DATA")
        .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data").to_owned());
    let path = PathBuf::from(dir).join("reallogs").join(name);
    match std::fs::read(&path) {
        Ok(bytes) => Some(bytes),
        Err(_) => {
            println!("skipping: {} is absent", path.display());
            None
        }
    }
}

fn median_rate_hz(times: impl Iterator<Item = u64>) -> f64 {
    let times: Vec<u64> = times.collect();
    let mut dt: Vec<u64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    dt.sort_unstable();
    1e6 / dt[dt.len() / 2] as f64
}

/// Mean specific force of the IMU samples in the first `span_us` of the log.
fn mean_force_at_start(log: &ImportedLog, span_us: u64) -> [f64; 3] {
    let t0 = log.imu[0].time_us;
    let early: Vec<&ImuRecord> = log
        .imu
        .iter()
        .filter(|r| r.time_us < t0.saturating_add(span_us))
        .collect();
    let n = early.len() as f64;
    [0, 1, 2].map(|i| {
        early
            .iter()
            .map(|r| r.specific_force_frd_m_s2[i])
            .sum::<f64>()
            / n
    })
}

fn assert_clean_and_ordered(log: &ImportedLog) {
    let c = &log.counts;
    assert_eq!(damage(c), 0, "{c:?}");
    assert!(!c.truncated);
    assert!(log.imu.windows(2).all(|w| w[0].time_us <= w[1].time_us));
    assert!(log.gnss.windows(2).all(|w| w[0].time_us <= w[1].time_us));
}

#[test]
fn real_sitl_log_reads_like_pyulog() {
    let Some(bytes) = real_log(SITL_LOG) else {
        return;
    };
    let log = read(&bytes).unwrap();
    assert_clean_and_ordered(&log);
    // pyulog 1.3: len(data['timestamp']) summed over multi_ids.
    for (key, n) in [
        ("imu", 4445),
        ("gnss", 260),
        ("attitude", 779),
        ("baro", 2295),
    ] {
        assert_eq!(record(&log, key), n, "{key}");
    }
    assert_eq!(
        (
            log.imu.len(),
            log.gnss.len(),
            log.attitude.len(),
            log.baro.len()
        ),
        (4445, 260, 779, 2295)
    );
    let imu_hz = median_rate_hz(log.imu.iter().map(|r| r.time_us.as_us()));
    assert!((200.0..230.0).contains(&imu_hz), "IMU {imu_hz} Hz");
    let gps_hz = median_rate_hz(log.gnss.iter().map(|r| r.time_us.as_us()));
    assert!((9.5..10.5).contains(&gps_hz), "GPS {gps_hz} Hz");
    assert!(log.gnss.iter().all(|g| g.fix_type == FixType::Fix3d));
    // On the ground throughout: |f| ≈ g, pointing up (z negative in FRD).
    let f = mean_force_at_start(&log, u64::MAX / 2);
    let norm = f.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!((norm - 9.8).abs() < 0.15 && f[2] < -9.6, "{f:?}");
    let o = log.origin.unwrap();
    assert!((o.lat_deg - 40.7423).abs() < 1e-3 && (o.lon_deg + 74.1793).abs() < 1e-3);
    assert!(
        log.firmware
            .as_deref()
            .is_some_and(|s| s.starts_with("PX4 v1.8.0"))
    );
    assert_eq!(log.modes.len(), 1);
    assert_eq!(log.modes[0].name, "AUTO_RTL");
    assert_eq!(
        log.armed.iter().map(|a| a.armed).collect::<Vec<_>>(),
        [false]
    );
    assert!(
        log.baro
            .iter()
            .all(|b| (900.0..1100.0).contains(&b.pressure_hpa))
    );
}

#[test]
fn real_events_log_reads_like_pyulog() {
    let Some(bytes) = real_log(EVENTS_LOG) else {
        return;
    };
    let log = read(&bytes).unwrap();
    assert_clean_and_ordered(&log);
    for (key, n) in [
        ("imu", 7783),
        ("gnss", 583),
        ("attitude", 622),
        ("baro", 623),
    ] {
        assert_eq!(record(&log, key), n, "{key}");
    }
    // Both GNSS topics are logged; vehicle_gps_position is the one read.
    assert_eq!(record(&log, "sensor_gps"), 31);
    let imu_hz = median_rate_hz(log.imu.iter().map(|r| r.time_us.as_us()));
    assert!((245.0..255.0).contains(&imu_hz), "IMU {imu_hz} Hz");
    let gps_hz = median_rate_hz(log.gnss.iter().map(|r| r.time_us.as_us()));
    assert!((18.0..20.5).contains(&gps_hz), "GPS {gps_hz} Hz");
    let fixes = log.gnss.iter().filter(|g| g.fix_type.is_3d()).count();
    let share = fixes as f64 / log.gnss.len() as f64;
    assert!(
        (0.70..0.76).contains(&share),
        "3-D fix in {share} of samples"
    );
    let f = mean_force_at_start(&log, 1_000_000);
    let norm = f.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!((norm - 9.8).abs() < 0.15 && f[2] < -9.6, "{f:?}");
    let a = log.attitude[0];
    assert!(a.roll_rad.abs() < 0.05 && a.pitch_rad.abs() < 0.05);
    let names: Vec<&str> = log.modes.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "AUTO_LOITER",
            "AUTO_TAKEOFF",
            "AUTO_LOITER",
            "AUTO_RTL",
            "AUTO_LOITER"
        ]
    );
    let armed: Vec<bool> = log.armed.iter().map(|a| a.armed).collect();
    assert_eq!(armed, [false, true, false]);
    let o = log.origin.unwrap();
    assert!((o.lat_deg - 47.397_741_8).abs() < 1e-6 && (o.alt_msl_m - 487.96).abs() < 0.01);
}

#[test]
fn real_logs_global_position() {
    for name in [SITL_LOG, EVENTS_LOG] {
        let Some(bytes) = real_log(name) else {
            return;
        };
        let log = read(&bytes).unwrap();
        let (moving, headed) = crate::logs::assert_global_near_first_fix(&log, 1_000.0, name);
        assert_eq!(record(&log, "global"), log.global.len() as u64, "{name}");
        assert!(moving > 0 && headed == log.global.len(), "{name}");
    }
}

/// (start, end) of each message of a clean file.
fn message_spans(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut pos = FILE_HEADER_LEN;
    while pos + MSG_HEADER_LEN <= bytes.len() {
        let size = usize::from(u16::from_le_bytes([bytes[pos], bytes[pos + 1]]));
        let end = pos + MSG_HEADER_LEN + size;
        spans.push((pos, end));
        pos = end;
    }
    spans
}

#[test]
fn real_logs_cut_mid_message_are_truncated() {
    for name in [SITL_LOG, EVENTS_LOG] {
        let Some(bytes) = real_log(name) else {
            return;
        };
        let full = read(&bytes).unwrap();
        let spans = message_spans(&bytes);
        let n = spans.len();
        for k in [
            0,
            1,
            2,
            5,
            n / 7,
            2 * n / 7,
            3 * n / 7,
            4 * n / 7,
            5 * n / 7,
            6 * n / 7,
            n - 1,
        ] {
            let (start, end) = spans[k];
            for cut in [start + 1, start + 3, (start + end) / 2, end - 1] {
                if cut <= start || cut >= end {
                    continue;
                }
                let log = read(&bytes[..cut]).unwrap();
                assert!(log.counts.truncated, "{name} cut at {cut}");
                assert_eq!(
                    log.counts.bad_records + log.counts.unknown_type,
                    0,
                    "{name} cut at {cut}"
                );
                assert!(log.imu.len() <= full.imu.len());
            }
            let log = read(&bytes[..start]).unwrap();
            assert!(!log.counts.truncated, "{name} cut at the boundary {start}");
        }
    }
}

/// Marsaglia's xorshift64: the tests' seeded positions and bytes.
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
        usize::try_from(self.next() % u64::try_from(n).unwrap()).unwrap()
    }
}

fn assert_sane(log: &ImportedLog) {
    for r in &log.imu {
        assert!(r.specific_force_frd_m_s2.iter().all(|v| v.is_finite()));
    }
    for g in &log.gnss {
        assert!(g.lat_deg.abs() <= 90.0 && g.lon_deg.abs() <= 180.0 && g.alt_msl_m.is_finite());
    }
    for a in &log.attitude {
        assert!(a.roll_rad.is_finite() && a.pitch_rad.is_finite() && a.yaw_rad.is_finite());
    }
    assert!(
        log.baro
            .iter()
            .all(|b| b.pressure_hpa > 0.0 && b.pressure_hpa.is_finite())
    );
    assert!(log.imu.windows(2).all(|w| w[0].time_us <= w[1].time_us));
}

#[test]
fn real_logs_with_flipped_bytes_never_panic() {
    let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
    let mut total_damage = 0;
    for name in [SITL_LOG, EVENTS_LOG] {
        let Some(clean) = real_log(name) else {
            return;
        };
        for trial in 0..12 {
            let mut bytes = clean.clone();
            // A third of the trials hit the definitions (formats, subscriptions).
            let span = if trial % 3 == 0 {
                100_000.min(bytes.len())
            } else {
                bytes.len()
            };
            let flips = [1, 4, 16, 64][trial % 4];
            for _ in 0..flips {
                let at = FILE_HEADER_LEN + rng.below(span - FILE_HEADER_LEN);
                bytes[at] ^= 1 << rng.below(8);
            }
            match read(&bytes) {
                Ok(log) => {
                    assert_sane(&log);
                    total_damage += damage(&log.counts);
                }
                Err(ULogError::IncompatibleFlags { .. }) => {}
                Err(e) => panic!("{name} trial {trial}: {e}"),
            }
        }
    }
    assert!(total_damage > 0, "no flip was ever noticed");
}

#[test]
fn real_logs_with_a_garbage_block_resync() {
    let mut rng = XorShift(42);
    for name in [SITL_LOG, EVENTS_LOG] {
        let Some(clean) = real_log(name) else {
            return;
        };
        let full = read(&clean).unwrap();
        let mut bytes = clean.clone();
        let at = bytes.len() * 2 / 5;
        for b in &mut bytes[at..at + 4_000] {
            *b = rng.next().to_le_bytes()[3];
        }
        let log = read(&bytes).unwrap();
        assert_sane(&log);
        assert!(
            log.counts.skipped_bytes >= 3_000,
            "{name}: {:?}",
            log.counts
        );
        assert!(
            log.imu.len() * 100 >= full.imu.len() * 97,
            "{name}: {} of {} IMU samples",
            log.imu.len(),
            full.imu.len()
        );
    }
}
