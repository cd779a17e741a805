//! The topics read into the link's vocabulary: which fields of each topic's layout
//! are used and how (the decoders), each topic's unwrapped `timestamp`, and the
//! conversion of the decoded records into the [`ImportedLog`] with its counts (value
//! checks, sorting, the fused global position, modes, arming and firmware).

use super::*;
use crate::time::VehicleUs;

// ---------------------------------------------------------------------------------
// Topics and their decoders

/// The topics read into the vocabulary (or the origin, modes and arming).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub(super) enum Topic {
    Imu,
    VehicleGps,
    SensorGps,
    Attitude,
    Baro,
    Status,
    LocalPosition,
    Home,
    GlobalPosition,
    Other,
}

impl Topic {
    pub(super) fn from_name(name: &str) -> Self {
        match name {
            "sensor_combined" => Self::Imu,
            "vehicle_gps_position" => Self::VehicleGps,
            "sensor_gps" => Self::SensorGps,
            "vehicle_attitude" => Self::Attitude,
            "vehicle_air_data" => Self::Baro,
            "vehicle_status" => Self::Status,
            "vehicle_local_position" => Self::LocalPosition,
            "home_position" => Self::Home,
            "vehicle_global_position" => Self::GlobalPosition,
            _ => Self::Other,
        }
    }

    /// The ULog topic name (the `records` key of a topic that is not a channel).
    pub(super) fn ulog_name(self) -> &'static str {
        match self {
            Self::Imu => "sensor_combined",
            Self::VehicleGps => "vehicle_gps_position",
            Self::SensorGps => "sensor_gps",
            Self::Attitude => "vehicle_attitude",
            Self::Baro => "vehicle_air_data",
            Self::Status => "vehicle_status",
            Self::LocalPosition => "vehicle_local_position",
            Self::Home => "home_position",
            Self::GlobalPosition => "vehicle_global_position",
            Self::Other => "other",
        }
    }
}

/// A number field and the factor to SI units.
#[derive(Debug, Clone, Copy)]
pub(super) struct Scaled {
    pub(super) field: FieldRef,
    pub(super) scale: f64,
}

impl Scaled {
    pub(super) fn read(self, data: &[u8]) -> Option<f64> {
        num(data, self.field, 0).map(|v| v * self.scale)
    }
}

/// The first of `candidates` (field name, scale) that the layout has.
pub(super) fn scaled(layout: &Layout, candidates: &[(&str, f64)]) -> Option<Scaled> {
    candidates.iter().find_map(|(name, scale)| {
        layout.get(name).map(|field| Scaled {
            field,
            scale: *scale,
        })
    })
}

#[derive(Debug, Clone, Copy)]
pub(super) struct ImuFields {
    pub(super) accel: FieldRef,
    pub(super) accel_relative: Option<FieldRef>,
}

#[derive(Debug, Clone, Copy)]
pub(super) struct GpsFields {
    pub(super) lat_deg: Scaled,
    pub(super) lon_deg: Scaled,
    pub(super) alt_msl_m: Scaled,
    pub(super) alt_ellipsoid_m: Option<Scaled>,
    pub(super) fix_type: FieldRef,
    pub(super) eph_m: Option<FieldRef>,
    pub(super) epv_m: Option<FieldRef>,
    pub(super) hdop: Option<FieldRef>,
    pub(super) vdop: Option<FieldRef>,
    pub(super) vel_m_s: Option<FieldRef>,
    pub(super) cog_rad: Option<FieldRef>,
    pub(super) s_acc_m_s: Option<FieldRef>,
    pub(super) heading_acc_rad: Option<FieldRef>,
    pub(super) satellites_used: Option<FieldRef>,
}

#[derive(Debug, Clone, Copy)]
pub(super) struct StatusFields {
    pub(super) nav_state: Option<FieldRef>,
    pub(super) arming_state: Option<FieldRef>,
}

#[derive(Debug, Clone, Copy)]
pub(super) struct LocalPositionFields {
    pub(super) xy_global: FieldRef,
    pub(super) ref_lat: FieldRef,
    pub(super) ref_lon: FieldRef,
    pub(super) ref_alt: FieldRef,
    /// `vx`, `vy`, `vz` (m/s, NED).
    pub(super) vel: Option<[FieldRef; 3]>,
    /// `heading` (older PX4: `yaw`), rad.
    pub(super) heading: Option<FieldRef>,
}

#[derive(Debug, Clone, Copy)]
pub(super) struct GlobalFields {
    pub(super) lat: FieldRef,
    pub(super) lon: FieldRef,
    pub(super) alt: FieldRef,
    /// `vel_n`, `vel_e`, `vel_d` (older PX4), m/s.
    pub(super) vel: Option<[FieldRef; 3]>,
    /// `yaw` (older PX4), rad.
    pub(super) yaw: Option<FieldRef>,
}

/// A `vehicle_global_position` record, read: time (µs), lat, lon (deg), alt (m
/// AMSL), its own velocity (m/s NED) and heading (rad) when the topic has them.
pub(super) type GlobalRaw = (u64, [f64; 3], Option<[f64; 3]>, Option<f64>);
/// A `vehicle_local_position` sample: time (µs), velocity (m/s NED), heading (rad).
pub(super) type LocalRaw = (u64, Option<[f64; 3]>, Option<f64>);

#[derive(Debug, Clone, Copy)]
pub(super) struct HomeFields {
    pub(super) lat: FieldRef,
    pub(super) lon: FieldRef,
    pub(super) alt: FieldRef,
    pub(super) valid_hpos: Option<FieldRef>,
    pub(super) valid_alt: Option<FieldRef>,
}

/// How a topic's bytes become a record.
#[derive(Debug, Clone)]
pub(super) enum Decoder {
    Imu(ImuFields),
    Gps(Box<GpsFields>),
    Attitude { q: FieldRef },
    Baro { pressure_pa: FieldRef },
    Status(StatusFields),
    LocalPosition(Box<LocalPositionFields>),
    Home(HomeFields),
    GlobalPosition(Box<GlobalFields>),
}

impl Decoder {
    /// The decoder for `topic` when its layout has the fields it needs.
    pub(super) fn build(topic: Topic, l: &Layout) -> Option<Self> {
        Some(match topic {
            Topic::Imu => Self::Imu(ImuFields {
                accel: l.get_n("accelerometer_m_s2", 3)?,
                accel_relative: l.get("accelerometer_timestamp_relative"),
            }),
            Topic::VehicleGps | Topic::SensorGps => Self::Gps(Box::new(GpsFields {
                lat_deg: scaled(l, &[("latitude_deg", 1.0), ("lat", 1e-7)])?,
                lon_deg: scaled(l, &[("longitude_deg", 1.0), ("lon", 1e-7)])?,
                alt_msl_m: scaled(l, &[("altitude_msl_m", 1.0), ("alt", 1e-3)])?,
                alt_ellipsoid_m: scaled(
                    l,
                    &[("altitude_ellipsoid_m", 1.0), ("alt_ellipsoid", 1e-3)],
                ),
                fix_type: l.get("fix_type")?,
                eph_m: l.get("eph"),
                epv_m: l.get("epv"),
                hdop: l.get("hdop"),
                vdop: l.get("vdop"),
                vel_m_s: l.get("vel_m_s"),
                cog_rad: l.get("cog_rad"),
                s_acc_m_s: l.get("s_variance_m_s"),
                heading_acc_rad: l.get("heading_accuracy"),
                satellites_used: l.get("satellites_used"),
            })),
            Topic::Attitude => Self::Attitude {
                q: l.get_n("q", 4)?,
            },
            Topic::Baro => Self::Baro {
                pressure_pa: l.get("baro_pressure_pa")?,
            },
            Topic::Status => {
                let fields = StatusFields {
                    nav_state: l.get("nav_state"),
                    arming_state: l.get("arming_state"),
                };
                if fields.nav_state.is_none() && fields.arming_state.is_none() {
                    return None;
                }
                Self::Status(fields)
            }
            Topic::LocalPosition => Self::LocalPosition(Box::new(LocalPositionFields {
                xy_global: l.get("xy_global")?,
                ref_lat: l.get("ref_lat")?,
                ref_lon: l.get("ref_lon")?,
                ref_alt: l.get("ref_alt")?,
                vel: l
                    .get("vx")
                    .zip(l.get("vy"))
                    .zip(l.get("vz"))
                    .map(|((x, y), z)| [x, y, z]),
                heading: l.get("heading").or_else(|| l.get("yaw")),
            })),
            Topic::GlobalPosition => Self::GlobalPosition(Box::new(GlobalFields {
                lat: l.get("lat")?,
                lon: l.get("lon")?,
                alt: l.get("alt")?,
                vel: l
                    .get("vel_n")
                    .zip(l.get("vel_e"))
                    .zip(l.get("vel_d"))
                    .map(|((n, e), d)| [n, e, d]),
                yaw: l.get("yaw"),
            })),
            Topic::Home => Self::Home(HomeFields {
                lat: l.get("lat")?,
                lon: l.get("lon")?,
                alt: l.get("alt")?,
                valid_hpos: l.get("valid_hpos"),
                valid_alt: l.get("valid_alt"),
            }),
            Topic::Other => return None,
        })
    }
}

/// A topic's `timestamp`, unwrapped when narrower than 64 bits (the guide asks readers
/// to handle the wrap-around of u32 / u16 / u8 stamps).
#[derive(Debug, Clone, Copy)]
pub(super) struct Clock {
    pub(super) field: FieldRef,
    /// 1 for µs, 1000 for the u8 stamp (ms).
    pub(super) unit_us: u64,
    pub(super) bits: u32,
    pub(super) last_raw: Option<u64>,
    pub(super) wraps: u64,
}

impl Clock {
    pub(super) fn new(field: FieldRef) -> Option<Self> {
        let (bits, unit_us) = match field.ty {
            Basic::U64 => (64, 1),
            Basic::U32 => (32, 1),
            Basic::U16 => (16, 1),
            Basic::U8 => (8, 1000),
            _ => return None,
        };
        Some(Self {
            field,
            unit_us,
            bits,
            last_raw: None,
            wraps: 0,
        })
    }

    pub(super) fn time_us(&mut self, data: &[u8]) -> Option<u64> {
        let at = self.field.offset;
        let raw = match self.field.ty {
            Basic::U64 => u64_at(data, at)?,
            Basic::U32 => u64::from(u32_at(data, at)?),
            Basic::U16 => u64::from(u16_at(data, at)?),
            _ => u64::from(*data.get(at)?),
        };
        if self.bits >= 64 {
            return Some(raw);
        }
        if self.last_raw.is_some_and(|last| raw < last) {
            self.wraps = self.wraps.saturating_add(1);
        }
        self.last_raw = Some(raw);
        let span = 1u64.checked_shl(self.bits)?;
        self.wraps
            .checked_mul(span)?
            .checked_add(raw)?
            .checked_mul(self.unit_us)
    }
}

/// One `A` subscription.
#[derive(Debug, Clone)]
pub(super) struct Subscription {
    pub(super) topic: Topic,
    pub(super) multi_id: u8,
    pub(super) size_min: usize,
    pub(super) size_full: usize,
    pub(super) clock: Option<Clock>,
    pub(super) decoder: Option<Decoder>,
}

// ---------------------------------------------------------------------------------
// Records

impl Sink {
    pub(super) fn reject(&mut self) {
        self.counts.rejected_values += 1;
    }

    /// Counts one record of `sub` and decodes it when it is the primary instance.
    pub(super) fn record(&mut self, sub: &mut Subscription, data: &[u8]) {
        let count = self
            .per_topic
            .entry(sub.topic)
            .or_default()
            .entry(sub.multi_id)
            .or_default();
        *count += 1;
        if sub.topic == Topic::Other || sub.multi_id != 0 {
            return;
        }
        let (Some(decoder), Some(clock)) = (sub.decoder.as_ref(), sub.clock.as_mut()) else {
            // A topic of ours whose format lacks the fields read from it.
            self.counts.bad_records += 1;
            return;
        };
        let Some(time_us) = clock.time_us(data).filter(|t| *t > 0) else {
            self.reject();
            return;
        };
        match decoder {
            Decoder::Imu(f) => self.decode_imu(*f, time_us, data),
            Decoder::Gps(f) => {
                if let Some(fix) = self.decode_gps(f, time_us, data) {
                    match sub.topic {
                        Topic::VehicleGps => self.gnss_vehicle.push(fix),
                        _ => self.gnss_sensor.push(fix),
                    }
                }
            }
            Decoder::Attitude { q } => self.decode_attitude(*q, time_us, data),
            Decoder::Baro { pressure_pa } => match num(data, *pressure_pa, 0) {
                Some(p) if in_range(p, PRESSURE_RANGE_PA) => {
                    self.baro.push(BaroRecord {
                        time_us: VehicleUs::from_us(time_us),
                        pressure_hpa: p / 100.0,
                    });
                }
                _ => self.reject(),
            },
            Decoder::Status(f) => {
                let read = |field: Option<FieldRef>| {
                    field
                        .and_then(|f| int(data, f, 0))
                        .and_then(|v| u8::try_from(v).ok())
                };
                self.status
                    .push((time_us, read(f.nav_state), read(f.arming_state)));
            }
            Decoder::LocalPosition(f) => self.decode_local_position(**f, time_us, data),
            Decoder::Home(f) => self.decode_home(*f, time_us, data),
            Decoder::GlobalPosition(f) => self.decode_global(**f, time_us, data),
        }
    }

    pub(super) fn decode_imu(&mut self, f: ImuFields, time_us: u64, data: &[u8]) {
        let mut accel = [0.0; 3];
        for (i, a) in accel.iter_mut().enumerate() {
            match num(data, f.accel, i) {
                Some(v) if v.is_finite() && v.abs() <= MAX_ACCEL_M_S2 => *a = v,
                _ => return self.reject(),
            }
        }
        // SensorCombined.msg: the accelerometer sample is at timestamp + relative, and
        // RELATIVE_TIMESTAMP_INVALID says the accelerometer values are invalid.
        let relative = f.accel_relative.and_then(|r| int(data, r, 0)).unwrap_or(0);
        if relative == RELATIVE_TIMESTAMP_INVALID {
            return self.reject();
        }
        let Some(time_us) = u64::try_from(i128::from(time_us) + i128::from(relative))
            .ok()
            .filter(|t| *t > 0)
        else {
            return self.reject();
        };
        self.imu.push(ImuRecord {
            source: ImuSource::FlightLog,
            time_us: VehicleUs::from_us(time_us),
            specific_force_frd_m_s2: accel,
        });
    }

    pub(super) fn decode_gps(
        &mut self,
        f: &GpsFields,
        time_us: u64,
        data: &[u8],
    ) -> Option<GpsRaw> {
        let fix_type = match int(data, f.fix_type, 0).and_then(fix_type) {
            Some(t) => t,
            None => {
                self.reject();
                return None;
            }
        };
        let lat = f.lat_deg.read(data).filter(|v| v.abs() <= 90.0);
        let lon = f.lon_deg.read(data).filter(|v| v.abs() <= 180.0);
        let alt = f
            .alt_msl_m
            .read(data)
            .filter(|v| in_range(*v, GNSS_ALT_RANGE_M));
        let (Some(lat_deg), Some(lon_deg), Some(alt_msl_m)) = (lat, lon, alt) else {
            self.reject();
            return None;
        };
        let read = |field: Option<FieldRef>| field.and_then(|fr| num(data, fr, 0));
        let alt_ellipsoid = f.alt_ellipsoid_m.and_then(|s| s.read(data));
        let alt_ellipsoid_m = self.optional(alt_ellipsoid, GNSS_ALT_RANGE_M, false);
        let accuracy = (0.0, MAX_ACCURACY);
        let cog_deg = self
            .optional(read(f.cog_rad), (-TAU, TAU), false)
            .map(|c| c.to_degrees().rem_euclid(360.0));
        Some(GpsRaw {
            time_us: VehicleUs::from_us(time_us),
            lat_deg,
            lon_deg,
            alt_msl_m,
            alt_ellipsoid_m,
            hdop: self.optional(read(f.hdop), accuracy, true),
            vdop: self.optional(read(f.vdop), accuracy, true),
            ground_speed_m_s: self.optional(read(f.vel_m_s), (0.0, MAX_GNSS_SPEED_M_S), false),
            course_deg: cog_deg,
            fix_type,
            satellites_visible: f
                .satellites_used
                .and_then(|s| int(data, s, 0))
                .and_then(|n| u8::try_from(n).ok()),
            h_acc_m: self.optional(read(f.eph_m), accuracy, true),
            v_acc_m: self.optional(read(f.epv_m), accuracy, true),
            vel_acc_m_s: self.optional(read(f.s_acc_m_s), accuracy, true),
            hdg_acc_deg: self
                .optional(read(f.heading_acc_rad), (0.0, TAU), true)
                .map(f64::to_degrees),
        })
    }

    /// An optional value: `None` when absent (or zero and `zero_unset`, PX4's "not
    /// known"), counted rejected and `None` when NaN, infinite or outside `range`.
    pub(super) fn optional(
        &mut self,
        v: Option<f64>,
        range: (f64, f64),
        zero_unset: bool,
    ) -> Option<f64> {
        match v {
            None => None,
            Some(x) if zero_unset && x == 0.0 => None,
            Some(x) if x.is_finite() && in_range(x, range) => Some(x),
            Some(_) => {
                self.reject();
                None
            }
        }
    }

    pub(super) fn decode_attitude(&mut self, f: FieldRef, time_us: u64, data: &[u8]) {
        let mut q = [0.0; 4];
        for (i, c) in q.iter_mut().enumerate() {
            match num(data, f, i) {
                Some(v) if v.is_finite() => *c = v,
                _ => return self.reject(),
            }
        }
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return self.reject();
        }
        let [w, x, y, z] = q.map(|c| c / norm);
        let (roll_rad, pitch_rad, yaw_rad) = euler_321_from_quaternion(w, x, y, z);
        self.attitude.push(AttitudeRecord {
            time_us: VehicleUs::from_us(time_us),
            roll_rad,
            pitch_rad,
            yaw_rad,
        });
    }

    pub(super) fn decode_local_position(
        &mut self,
        f: LocalPositionFields,
        time_us: u64,
        data: &[u8],
    ) {
        let speed = (-MAX_GNSS_SPEED_M_S, MAX_GNSS_SPEED_M_S);
        let vel = f.vel.and_then(|[x, y, z]| {
            let v = [x, y, z].map(|c| num(data, c, 0));
            match v {
                [Some(x), Some(y), Some(z)] if [x, y, z].iter().all(|c| in_range(*c, speed)) => {
                    Some([x, y, z])
                }
                // NaN when the estimator has no velocity: this sample gives none.
                _ => {
                    self.reject();
                    None
                }
            }
        });
        let heading = self.optional(f.heading.and_then(|h| num(data, h, 0)), (-TAU, TAU), false);
        if vel.is_some() || heading.is_some() {
            self.local.push((time_us, vel, heading));
        }
        if self.origin_local.is_some() || int(data, f.xy_global, 0).unwrap_or(0) == 0 {
            return;
        }
        match origin(
            time_us,
            num(data, f.ref_lat, 0),
            num(data, f.ref_lon, 0),
            num(data, f.ref_alt, 0),
        ) {
            Some(o) => self.origin_local = Some(o),
            None => self.reject(),
        }
    }

    pub(super) fn decode_home(&mut self, f: HomeFields, time_us: u64, data: &[u8]) {
        let flag =
            |field: Option<FieldRef>| field.is_none_or(|f| int(data, f, 0).unwrap_or(0) != 0);
        if self.origin_home.is_some() || !flag(f.valid_hpos) || !flag(f.valid_alt) {
            return;
        }
        match origin(
            time_us,
            num(data, f.lat, 0),
            num(data, f.lon, 0),
            num(data, f.alt, 0),
        ) {
            Some(o) => self.origin_home = Some(o),
            None => self.reject(),
        }
    }

    /// A `vehicle_global_position` record: NaN or out-of-range position or velocity
    /// drops it (counted); a bad `yaw` only loses the heading (counted).
    pub(super) fn decode_global(&mut self, f: GlobalFields, time_us: u64, data: &[u8]) {
        let lat = num(data, f.lat, 0).filter(|v| v.abs() <= 90.0);
        let lon = num(data, f.lon, 0).filter(|v| v.abs() <= 180.0);
        let alt = num(data, f.alt, 0).filter(|v| in_range(*v, GNSS_ALT_RANGE_M));
        let (Some(lat), Some(lon), Some(alt)) = (lat, lon, alt) else {
            return self.reject();
        };
        let speed = (-MAX_GNSS_SPEED_M_S, MAX_GNSS_SPEED_M_S);
        let vel = match f.vel.map(|v| v.map(|c| num(data, c, 0))) {
            None => None,
            Some([Some(n), Some(e), Some(d)]) if [n, e, d].iter().all(|c| in_range(*c, speed)) => {
                Some([n, e, d])
            }
            Some(_) => return self.reject(),
        };
        let yaw = self.optional(f.yaw.and_then(|y| num(data, y, 0)), (-TAU, TAU), false);
        self.global.push((time_us, [lat, lon, alt], vel, yaw));
    }

    pub(super) fn finish(mut self) -> ImportedLog {
        // vehicle_gps_position is what PX4's estimator uses (the sensors module's
        // selection or blend of the receivers, at the receivers' full rate), while
        // sensor_gps is each receiver's raw output, logged at a lower rate by default:
        // the former when the log has it.
        let use_vehicle = self
            .per_topic
            .get(&Topic::VehicleGps)
            .is_some_and(|m| m.values().sum::<u64>() > 0);
        let (gnss_topic, other_gnss) = if use_vehicle {
            (Topic::VehicleGps, Topic::SensorGps)
        } else {
            (Topic::SensorGps, Topic::VehicleGps)
        };
        let gnss = if use_vehicle {
            std::mem::take(&mut self.gnss_vehicle)
        } else {
            std::mem::take(&mut self.gnss_sensor)
        };
        self.fill_counts(gnss_topic, other_gnss);

        let mut backwards = 0u64;
        let mut imu = self.imu;
        backwards += sort_by_time(&mut imu, |r| r.time_us.as_us());
        let mut gnss = gnss;
        backwards += sort_by_time(&mut gnss, |r| r.time_us.as_us());
        let mut attitude = self.attitude;
        backwards += sort_by_time(&mut attitude, |r| r.time_us.as_us());
        let mut baro = self.baro;
        backwards += sort_by_time(&mut baro, |r| r.time_us.as_us());
        let mut status = self.status;
        backwards += sort_by_time(&mut status, |s| s.0);
        let mut global = self.global;
        backwards += sort_by_time(&mut global, |g| g.0);
        let mut local = self.local;
        sort_by_time(&mut local, |l| l.0);
        let home_alt_m = self
            .origin_home
            .or(self.origin_local)
            .map_or(0.0, |o| o.alt_msl_m);
        let global = fuse_global(&global, &local, home_alt_m);
        if backwards > 0 {
            self.counts
                .records
                .insert("time_backwards".to_owned(), backwards);
        }
        let (modes, armed) = changes(&status);
        let firmware = firmware(self.sys_name, self.ver_sw, self.ver_sw_release);
        ImportedLog {
            format: LogFormat::ULog,
            autopilot: Autopilot::Px4,
            firmware,
            imu,
            gnss,
            attitude,
            baro,
            global,
            modes,
            armed,
            origin: self.origin_local.or(self.origin_home),
            counts: self.counts,
        }
    }

    pub(super) fn fill_counts(&mut self, gnss_topic: Topic, other_gnss: Topic) {
        let channels = [
            (Topic::Imu, "imu"),
            (gnss_topic, "gnss"),
            (Topic::Attitude, "attitude"),
            (Topic::Baro, "baro"),
            (Topic::GlobalPosition, "global"),
        ];
        for (topic, key) in channels {
            let per_instance = self.per_topic.remove(&topic).unwrap_or_default();
            self.counts
                .records
                .insert(key.to_owned(), per_instance.values().sum());
            self.counts.instances.insert(key.to_owned(), per_instance);
        }
        for topic in [other_gnss, Topic::Status, Topic::LocalPosition, Topic::Home] {
            if let Some(per_instance) = self.per_topic.get(&topic) {
                self.counts
                    .records
                    .insert(topic.ulog_name().to_owned(), per_instance.values().sum());
            }
        }
        for (key, n) in [
            ("dropout", self.dropouts),
            ("dropout_ms", self.dropout_ms),
            ("logged_string", self.logged_strings),
        ] {
            if n > 0 {
                self.counts.records.insert(key.to_owned(), n);
            }
        }
    }
}

/// The estimator's records with the velocity and heading they lack from the local
/// position nearest in time (module doc), above home by `home_alt_m`.
pub(super) fn fuse_global(
    global: &[GlobalRaw],
    local: &[LocalRaw],
    home_alt_m: f64,
) -> Vec<GlobalRecord> {
    let local_vel: Vec<(u64, [f64; 3])> =
        local.iter().filter_map(|l| l.1.map(|v| (l.0, v))).collect();
    let local_heading: Vec<(u64, f64)> =
        local.iter().filter_map(|l| l.2.map(|h| (l.0, h))).collect();
    global
        .iter()
        .map(|&(time_us, [lat_deg, lon_deg, alt_msl_m], vel, yaw)| {
            // No velocity within reach: 0, the position is what the record is for.
            let [vn, ve, vd] = vel
                .or_else(|| nearest(&local_vel, time_us, |v| v.0).map(|v| v.1))
                .unwrap_or([0.0; 3]);
            let heading = yaw.or_else(|| nearest(&local_heading, time_us, |h| h.0).map(|h| h.1));
            GlobalRecord {
                time_us,
                position: GlobalPosition {
                    time_boot_ms: boot_ms(time_us),
                    lat_deg,
                    lon_deg,
                    alt_msl_m,
                    relative_alt_m: alt_msl_m - home_alt_m,
                    vn_m_s: vn,
                    ve_m_s: ve,
                    vd_m_s: vd,
                    heading_deg: heading.map(|h| h.to_degrees().rem_euclid(360.0)),
                },
            }
        })
        .collect()
}

pub(super) fn in_range(v: f64, (lo, hi): (f64, f64)) -> bool {
    (lo..=hi).contains(&v)
}

/// A valid origin from latitude, longitude (deg) and altitude (m MSL).
pub(super) fn origin(
    time_us: u64,
    lat: Option<f64>,
    lon: Option<f64>,
    alt: Option<f64>,
) -> Option<LogOrigin> {
    let lat_deg = lat.filter(|v| v.is_finite() && v.abs() <= 90.0)?;
    let lon_deg = lon.filter(|v| v.is_finite() && v.abs() <= 180.0)?;
    let alt_msl_m = alt.filter(|v| v.is_finite() && in_range(*v, GNSS_ALT_RANGE_M))?;
    // (0, 0) is an unset reference, not a place anyone flies from.
    if lat_deg == 0.0 && lon_deg == 0.0 {
        return None;
    }
    Some(LogOrigin {
        time_us,
        lat_deg,
        lon_deg,
        alt_msl_m,
    })
}

/// Stable sort by time; returns how many records were earlier than the one before.
pub(super) fn sort_by_time<T>(records: &mut [T], time: impl Fn(&T) -> u64) -> u64 {
    let backwards = records
        .windows(2)
        .filter(|w| matches!(w, [a, b] if time(b) < time(a)))
        .count();
    records.sort_by_key(&time);
    u64::try_from(backwards).unwrap_or(u64::MAX)
}

/// PX4's `fix_type` (`SensorGps.msg`: 0–1 none, 2 2D, 3 3D, 4 RTCM code differential,
/// 5 RTK float, 6 RTK fixed, 8 extrapolated) as the vocabulary's [`FixType`]. 7 is not
/// a PX4 value and is read as MAVLink's (static); an extrapolated position is not a
/// measurement, so it is no fix. Anything else is `None` (rejected).
pub(super) fn fix_type(v: i64) -> Option<FixType> {
    Some(match v {
        0 | 1 | 8 => FixType::NoFix,
        2 => FixType::Fix2d,
        3 => FixType::Fix3d,
        4 => FixType::Dgps,
        5 => FixType::RtkFloat,
        6 => FixType::RtkFixed,
        7 => FixType::Static,
        _ => return None,
    })
}

/// Roll, pitch, yaw (rad; Tait-Bryan 3-2-1, yaw clockwise from north) of the rotation
/// body FRD → NED given by the unit Hamilton quaternion (w, x, y, z).
///
/// With the rotation matrix of the quaternion
/// R = [[1−2(y²+z²), 2(xy−wz), 2(xz+wy)], [2(xy+wz), 1−2(x²+z²), 2(yz−wx)],
///      [2(xz−wy), 2(yz+wx), 1−2(x²+y²)]]
/// and R = Rz(ψ)·Ry(θ)·Rx(φ): φ = atan2(R₃₂, R₃₃), θ = asin(−R₃₁), ψ = atan2(R₂₁, R₁₁);
/// at θ = ±90° (within 1e-3 rad) roll is set to 0 and the yaw read from R₁₃, R₂₃. These
/// are the formulas of PX4's own matrix library (`matrix/Dcm.hpp` for R,
/// `matrix/Euler.hpp`, "Euler angle tait-bryan body 3-2-1", for the angles), so the
/// angles are the ones PX4 reports for the same quaternion.
pub(super) fn euler_321_from_quaternion(w: f64, x: f64, y: f64, z: f64) -> (f64, f64, f64) {
    let r11 = 1.0 - 2.0 * (y * y + z * z);
    let r21 = 2.0 * (x * y + w * z);
    let r31 = 2.0 * (x * z - w * y);
    let r32 = 2.0 * (y * z + w * x);
    let r33 = 1.0 - 2.0 * (x * x + y * y);
    let r13 = 2.0 * (x * z + w * y);
    let r23 = 2.0 * (y * z - w * x);
    let pitch = (-r31).clamp(-1.0, 1.0).asin();
    let half_pi = std::f64::consts::FRAC_PI_2;
    if (pitch - half_pi).abs() < 1e-3 {
        (0.0, pitch, r23.atan2(r13))
    } else if (pitch + half_pi).abs() < 1e-3 {
        (0.0, pitch, (-r23).atan2(-r13))
    } else {
        (r32.atan2(r33), pitch, r21.atan2(r11))
    }
}

/// PX4's `vehicle_status.nav_state` names (`msg/VehicleStatus.msg`). Values whose
/// meaning changed across PX4 versions (6–9, 11, 16) get no name.
pub(super) fn nav_state_name(n: u8) -> &'static str {
    match n {
        0 => "MANUAL",
        1 => "ALTCTL",
        2 => "POSCTL",
        3 => "AUTO_MISSION",
        4 => "AUTO_LOITER",
        5 => "AUTO_RTL",
        10 => "ACRO",
        12 => "DESCEND",
        13 => "TERMINATION",
        14 => "OFFBOARD",
        15 => "STAB",
        17 => "AUTO_TAKEOFF",
        18 => "AUTO_LAND",
        19 => "AUTO_FOLLOW_TARGET",
        20 => "AUTO_PRECLAND",
        21 => "ORBIT",
        22 => "AUTO_VTOL_TAKEOFF",
        23 => "EXTERNAL1",
        24 => "EXTERNAL2",
        25 => "EXTERNAL3",
        26 => "EXTERNAL4",
        27 => "EXTERNAL5",
        28 => "EXTERNAL6",
        29 => "EXTERNAL7",
        30 => "EXTERNAL8",
        _ => "",
    }
}

/// `arming_state` 2 is ARMED (`VehicleStatus.msg`); older PX4 also has 3,
/// ARMED_ERROR, armed too.
pub(super) fn is_armed(arming_state: u8) -> bool {
    matches!(arming_state, 2 | 3)
}

/// The first state and every change of mode and of armed, from time-ordered status.
pub(super) fn changes(
    status: &[(u64, Option<u8>, Option<u8>)],
) -> (Vec<ModeChange>, Vec<ArmedChange>) {
    let mut modes = Vec::new();
    let mut armed = Vec::new();
    let mut last_nav = None;
    let mut last_armed = None;
    for &(time_us, nav, arming) in status {
        if let Some(n) = nav
            && last_nav != Some(n)
        {
            last_nav = Some(n);
            modes.push(ModeChange {
                time_us,
                custom_mode: u32::from(n),
                name: nav_state_name(n).to_owned(),
            });
        }
        if let Some(a) = arming.map(is_armed)
            && last_armed != Some(a)
        {
            last_armed = Some(a);
            armed.push(ArmedChange { time_us, armed: a });
        }
    }
    (modes, armed)
}

/// `sys_name`, the release decoded from `ver_sw_release` (0xAABBCCTT: major, minor,
/// patch, type: ≥ 192 rc, ≥ 128 beta, ≥ 64 alpha, < 64 development, 255 release) and
/// the git hash `ver_sw`, e.g. "PX4 v1.15.0-dev (git cb09dde6…)".
pub(super) fn firmware(
    sys_name: Option<String>,
    ver_sw: Option<String>,
    release: Option<u32>,
) -> Option<String> {
    let release = release.filter(|r| *r != 0).map(|r| {
        let [major, minor, patch, kind] = r.to_be_bytes();
        let suffix = match kind {
            255 => "",
            192.. => "-rc",
            128.. => "-beta",
            64.. => "-alpha",
            _ => "-dev",
        };
        format!("v{major}.{minor}.{patch}{suffix}")
    });
    let git = ver_sw
        .filter(|s| !s.is_empty())
        .map(|s| format!("(git {s})"));
    let parts: Vec<String> = [sys_name.filter(|s| !s.is_empty()), release, git]
        .into_iter()
        .flatten()
        .collect();
    (!parts.is_empty()).then(|| parts.join(" "))
}
