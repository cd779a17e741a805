//! Typed, validated telemetry: the ONE conversion from received MAVLink messages to
//! what the monitor's tick consumes (one decode path: live links, replay and tests).
//!
//! Conversions happen here and only here (conversions only at the link
//! boundary): lat/lon degE7 → degrees, altitudes mm → m, speeds cm/s → m/s, headings
//! cdeg → degrees, GNSS accuracies mm → m; "unknown" sentinels (UINT16_MAX, 0 for
//! MAVLink 2 extension fields) become `None`.
//!
//! Invariants of every value this module returns:
//! - all floats are finite; latitudes lie in [−90°, 90°], longitudes in [−180°, 180°],
//!   altitudes in [[`ALT_MIN_M`], [`ALT_MAX_M`]], speeds at most [`SPEED_MAX_M_S`];
//!   anything else is a typed [`TelemetryError`] and never reaches the tick;
//! - only messages from the target system (configured, or the first autopilot heard)
//!   are converted; the rest are [`Decoded::OtherSystem`];
//! - time going backwards on GLOBAL_POSITION_INT.time_boot_ms is reported once as
//!   [`TelemetryError::TimeWentBackwards`]; the reference then restarts from the new
//!   time (a reboot resets boot time; a stream that keeps jumping back is reported at
//!   every jump). GPS_RAW_INT.time_usec, the tick's clock, is checked by the daemon
//!   against its own monotonic clock instead (`daemon::clock`), where one stray stamp
//!   is dropped alone.
//!
//! Inertial samples: HIGHRES_IMU (m/s²), SCALED_IMU and RAW_IMU (mG: RAW_IMU
//! is read with ArduPilot's convention, which fills it with the same scaled values as
//! SCALED_IMU; 1 mG = 9.80665e-3 m/s²) become [`ImuRecord`]s, ATTITUDE an
//! [`AttitudeRecord`], SCALED_PRESSURE (hPa) a [`BaroRecord`]; every stamp becomes µs
//! since boot. A sample is rejected when a float is not finite, a specific-force axis
//! exceeds [`IMU_FORCE_MAX_M_S2`] (16 g), an angle lies outside ±2π, the pressure
//! outside [[`PRESSURE_MIN_HPA`], [`PRESSURE_MAX_HPA`]], or its stamp went backwards
//! on the previous sample of the same message (reported once, like
//! GLOBAL_POSITION_INT). HIGHRES_IMU's `abs_pressure` is not used: the barometer is
//! SCALED_PRESSURE only (one source per quantity). Which IMU message the monitor uses
//! when several arrive is the daemon's choice (`daemon::brain`).
//!
//! PARAM_VALUE becomes [`Telemetry::ParamValue`] (name without its NUL padding; a
//! non-finite value is rejected): the readiness check reads the autopilot's
//! parameters through it.
//!
//! Messages that are not telemetry for the tick (SYS_STATUS, …), our own
//! frames (component 191: a `--record` tlog holds both directions) and HEARTBEATs of
//! components that are not the autopilot (cameras, gimbals, companions: only the
//! autopilot's heartbeat is the vehicle's liveness) are [`Decoded::Ignored`]; every
//! message is counted by name in [`DecodeStats`].
//!
//! Commands to the companion: a COMMAND_LONG or COMMAND_INT whose target is exactly
//! the vehicle's system id and component [`COMPANION_COMPONENT_ID`] becomes
//! [`Telemetry::CompanionCommand`] whoever sent it (a GCS's command reaches us
//! through the autopilot's routing, with the GCS's system id; the transport pins
//! the link to the vehicle's address, so a stranger's datagram never gets here).
//! Commands to the autopilot, to other systems and broadcasts stay ignored.
//!
//! TIMESYNC from the vehicle with `tc1` = 0 (a request), broadcast (target 0/0, as
//! MAVLink 1 carries it) or addressed to the companion, becomes
//! [`Telemetry::TimesyncRequest`]; responses (`tc1` ≠ 0) and requests to other
//! components stay ignored.

use crate::time::VehicleUs;
use std::collections::BTreeMap;

use mavlink::Message;
use thiserror::Error;

use super::vocab::{
    AdsbVehicle, AttitudeRecord, BaroRecord, COMPANION_COMPONENT_ID, CommandAck, CommandResult,
    CompanionCommand, EkfStatus, FixType, GlobalOrigin, GlobalPosition, GpsRaw, Heartbeat,
    HomePosition, ImuRecord, ImuSource, ParamValue, SimState, SystemStatus, TargetSystem,
    Telemetry, TimesyncRequest,
};
use super::{MavHeader, MavMessage, dialect};

/// Lowest altitude accepted (m, MSL or ellipsoid): below the Dead Sea shore with margin.
pub const ALT_MIN_M: f64 = -1_000.0;
/// Highest altitude accepted (m): above any UAV or airliner ceiling.
pub const ALT_MAX_M: f64 = 50_000.0;
/// Highest speed accepted (m/s), per axis or ground speed: about Mach 1 at sea level,
/// beyond any UAV and any ADS-B target a UAV must deconflict with.
pub const SPEED_MAX_M_S: f64 = 340.0;
/// Largest GNSS accuracy or estimator variance accepted (m, m², or m/s).
pub const ACCURACY_MAX: f64 = 1.0e6;

/// Standard gravity g0, m/s² (1 mG = g0 / 1000).
pub const G0_M_S2: f64 = 9.80665;
/// Largest specific force accepted per axis (m/s²): 16 g, the widest common MEMS range.
pub const IMU_FORCE_MAX_M_S2: f64 = 16.0 * G0_M_S2;
/// Lowest static pressure accepted (hPa): about 9 km up.
pub const PRESSURE_MIN_HPA: f64 = 300.0;
/// Highest static pressure accepted (hPa): above any sea-level record.
pub const PRESSURE_MAX_HPA: f64 = 1_100.0;

/// Why a message was rejected before reaching the tick.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TelemetryError {
    /// A field lies outside its physical range.
    #[error("{message}.{field} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// MAVLink message name.
        message: &'static str,
        /// Field name (in the MAVLink definition).
        field: &'static str,
        /// The value, converted to the unit of `min`/`max`.
        value: f64,
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// A float field is NaN or infinite.
    #[error("{message}.{field} is not finite")]
    NotFinite {
        /// MAVLink message name.
        message: &'static str,
        /// Field name.
        field: &'static str,
    },
    /// A timestamp is earlier than the previous one of the same stream.
    #[error("{message}.{field} went backwards: {previous} -> {current}")]
    TimeWentBackwards {
        /// MAVLink message name.
        message: &'static str,
        /// Field name.
        field: &'static str,
        /// Previous timestamp (field units).
        previous: u64,
        /// This timestamp (field units).
        current: u64,
    },
}

impl TelemetryError {
    /// A short stable name for counting rejections by reason.
    #[must_use]
    pub fn reason(&self) -> &'static str {
        match self {
            Self::OutOfRange { .. } => "out_of_range",
            Self::NotFinite { .. } => "not_finite",
            Self::TimeWentBackwards { .. } => "time_went_backwards",
        }
    }
}

impl SystemStatus {
    fn from_mav(s: dialect::MavState) -> Self {
        use dialect::MavState as S;
        match s {
            S::MAV_STATE_UNINIT => Self::Uninit,
            S::MAV_STATE_BOOT => Self::Boot,
            S::MAV_STATE_CALIBRATING => Self::Calibrating,
            S::MAV_STATE_STANDBY => Self::Standby,
            S::MAV_STATE_ACTIVE => Self::Active,
            S::MAV_STATE_CRITICAL => Self::Critical,
            S::MAV_STATE_EMERGENCY => Self::Emergency,
            S::MAV_STATE_POWEROFF => Self::Poweroff,
            S::MAV_STATE_FLIGHT_TERMINATION => Self::FlightTermination,
        }
    }
}

/// What [`TelemetryDecoder::decode`] made of one message.
#[derive(Debug, Clone, PartialEq)]
pub enum Decoded {
    /// Telemetry for the tick.
    Telemetry(Telemetry),
    /// From the target system, but not a message the tick consumes.
    Ignored,
    /// From another system (or before the target is known): not ours.
    OtherSystem {
        /// The sender's system id.
        system_id: u32,
    },
}

/// Counts kept by the decoder (deterministic order: `BTreeMap`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DecodeStats {
    /// Every message handed to the decoder, by MAVLink name.
    pub messages: BTreeMap<&'static str, u64>,
    /// Telemetry produced, by [`Telemetry::kind`].
    pub telemetry: BTreeMap<&'static str, u64>,
    /// Messages of the target system that are not telemetry.
    pub ignored: u64,
    /// Messages from other systems (or before the target was known).
    pub other_system: u64,
    /// Rejections, by [`TelemetryError::reason`].
    pub rejected: BTreeMap<&'static str, u64>,
}

fn bump(map: &mut BTreeMap<&'static str, u64>, key: &'static str) {
    *map.entry(key).or_insert(0) += 1;
}

/// The stateful conversion: target-system filter, time monotonicity, counts.
#[derive(Debug, Clone)]
pub struct TelemetryDecoder {
    target: TargetSystem,
    locked_system: Option<u8>,
    last_global_time_ms: Option<u32>,
    /// Last stamp (µs) per inertial message: HIGHRES_IMU, SCALED_IMU, RAW_IMU,
    /// ATTITUDE, SCALED_PRESSURE.
    last_sample_us: [Option<u64>; 5],
    stats: DecodeStats,
}

impl TelemetryDecoder {
    /// A decoder listening to `target`.
    #[must_use]
    pub fn new(target: TargetSystem) -> Self {
        let locked_system = match target {
            TargetSystem::Fixed(id) => Some(id),
            TargetSystem::FirstAutopilot => None,
        };
        Self {
            target,
            locked_system,
            last_global_time_ms: None,
            last_sample_us: [None; 5],
            stats: DecodeStats::default(),
        }
    }

    /// The system id listened to, once known.
    #[must_use]
    pub fn target_system(&self) -> Option<u8> {
        self.locked_system
    }

    /// How the target is chosen.
    #[must_use]
    pub fn target(&self) -> TargetSystem {
        self.target
    }

    /// Counts so far.
    #[must_use]
    pub fn stats(&self) -> &DecodeStats {
        &self.stats
    }

    /// Convert one received message.
    ///
    /// # Errors
    /// [`TelemetryError`] when a field is NaN, out of range, or a timestamp went
    /// backwards; the message must then not reach the tick.
    pub fn decode(
        &mut self,
        header: &MavHeader,
        msg: &MavMessage,
    ) -> Result<Decoded, TelemetryError> {
        bump(&mut self.stats.messages, msg.message_name());
        let result = self.decode_inner(header, msg);
        match &result {
            Ok(Decoded::Telemetry(t)) => bump(&mut self.stats.telemetry, t.kind()),
            Ok(Decoded::Ignored) => self.stats.ignored += 1,
            Ok(Decoded::OtherSystem { .. }) => self.stats.other_system += 1,
            Err(e) => bump(&mut self.stats.rejected, e.reason()),
        }
        result
    }

    fn decode_inner(
        &mut self,
        header: &MavHeader,
        msg: &MavMessage,
    ) -> Result<Decoded, TelemetryError> {
        let Ok(system_id) = u8::try_from(header.system_id) else {
            return Ok(Decoded::OtherSystem {
                system_id: header.system_id,
            });
        };
        if self.locked_system.is_none()
            && let MavMessage::HEARTBEAT(hb) = msg
        {
            let beat = heartbeat(system_id, header.component_id, hb);
            if beat.is_autopilot() {
                self.locked_system = Some(system_id);
            }
        }
        // A command addressed to the companion itself comes from any sender on the
        // vehicle's link (a GCS's, routed by the autopilot: its system id is not
        // the vehicle's); the addressee, not the sender, makes it ours.
        if let Some(vehicle) = self.locked_system
            && let Some(c) = companion_command(vehicle, system_id, header.component_id, msg)
        {
            return Ok(Decoded::Telemetry(Telemetry::CompanionCommand(c)));
        }
        if self.locked_system != Some(system_id) {
            return Ok(Decoded::OtherSystem {
                system_id: header.system_id,
            });
        }
        if header.component_id == COMPANION_COMPONENT_ID {
            // Our own traffic (a `--record` tlog holds both directions).
            return Ok(Decoded::Ignored);
        }
        let telemetry = match msg {
            MavMessage::HEARTBEAT(hb) => {
                let beat = heartbeat(system_id, header.component_id, hb);
                if !beat.is_autopilot() {
                    // Cameras, gimbals, companions: not the vehicle's liveness.
                    return Ok(Decoded::Ignored);
                }
                Telemetry::Heartbeat(beat)
            }
            // GPS_RAW_INT's stamp is checked by the daemon against its own clock
            // (`daemon::clock`): a stamp-order check here would let one stray stamp
            // (2^64-1 from a stranger) become the reference and reject the next good
            // fix.
            MavMessage::GPS_RAW_INT(m) => Telemetry::GpsRaw(gps_raw(m)?),
            MavMessage::GLOBAL_POSITION_INT(m) => {
                let pos = global_position(m)?;
                let mut last = self.last_global_time_ms.map(u64::from);
                let checked = check_monotonic(
                    &mut last,
                    u64::from(pos.time_boot_ms),
                    "GLOBAL_POSITION_INT",
                    "time_boot_ms",
                );
                self.last_global_time_ms = Some(pos.time_boot_ms);
                checked?;
                Telemetry::GlobalPosition(pos)
            }
            MavMessage::ADSB_VEHICLE(m) => Telemetry::AdsbVehicle(adsb_vehicle(m)?),
            MavMessage::HOME_POSITION(m) => Telemetry::HomePosition(home_position(m)?),
            MavMessage::GPS_GLOBAL_ORIGIN(m) => {
                const M: &str = "GPS_GLOBAL_ORIGIN";
                Telemetry::GlobalOrigin(GlobalOrigin {
                    lat_deg: lat_e7(m.latitude, M, "latitude")?,
                    lon_deg: lon_e7(m.longitude, M, "longitude")?,
                    alt_msl_m: alt_mm(m.altitude, M, "altitude")?,
                })
            }
            MavMessage::COMMAND_ACK(m) => Telemetry::CommandAck(CommandAck {
                system_id,
                component_id: header.component_id,
                command_id: m.command as u32,
                result: CommandResult::from_mav(m.result),
                progress: m.progress,
                result_param2: m.result_param2,
                target_system: m.target_system,
                target_component: m.target_component,
            }),
            MavMessage::SIM_STATE(m) => Telemetry::SimState(sim_state(m)?),
            MavMessage::EKF_STATUS_REPORT(m) => Telemetry::EkfStatus(ekf_status(m)?),
            MavMessage::HIGHRES_IMU(m) => {
                let r = highres_imu(m)?;
                self.sample_time(0, r.time_us.as_us(), "HIGHRES_IMU", "time_usec")?;
                Telemetry::Imu(r)
            }
            MavMessage::SCALED_IMU(m) => {
                let r = scaled_imu(m)?;
                self.sample_time(1, r.time_us.as_us(), "SCALED_IMU", "time_boot_ms")?;
                Telemetry::Imu(r)
            }
            MavMessage::RAW_IMU(m) => {
                let r = raw_imu(m)?;
                self.sample_time(2, r.time_us.as_us(), "RAW_IMU", "time_usec")?;
                Telemetry::Imu(r)
            }
            MavMessage::ATTITUDE(m) => {
                let r = attitude(m)?;
                self.sample_time(3, r.time_us.as_us(), "ATTITUDE", "time_boot_ms")?;
                Telemetry::Attitude(r)
            }
            MavMessage::SCALED_PRESSURE(m) => {
                let r = scaled_pressure(m)?;
                self.sample_time(4, r.time_us.as_us(), "SCALED_PRESSURE", "time_boot_ms")?;
                Telemetry::Baro(r)
            }
            MavMessage::TIMESYNC(m) => {
                let target = (m.target_system, m.target_component);
                let to_us = target == (0, 0) || target == (system_id, COMPANION_COMPONENT_ID);
                if m.tc1 != 0 || !to_us {
                    return Ok(Decoded::Ignored);
                }
                Telemetry::TimesyncRequest(TimesyncRequest {
                    system_id,
                    component_id: header.component_id,
                    ts1_ns: m.ts1,
                })
            }
            MavMessage::PARAM_VALUE(m) => {
                // An integer parameter sent bytewise (PX4) may have any bit pattern.
                let param_type = m.param_type as u8;
                let is_float = matches!(
                    m.param_type,
                    dialect::MavParamType::MAV_PARAM_TYPE_REAL32
                        | dialect::MavParamType::MAV_PARAM_TYPE_REAL64
                );
                if is_float && !m.param_value.is_finite() {
                    return Err(TelemetryError::NotFinite {
                        message: "PARAM_VALUE",
                        field: "param_value",
                    });
                }
                let id: &[u8] = &m.param_id[..];
                let end = id.iter().position(|&b| b == 0).unwrap_or(id.len());
                Telemetry::ParamValue(ParamValue {
                    component_id: header.component_id,
                    name: String::from_utf8_lossy(&id[..end]).into_owned(),
                    value: m.param_value,
                    param_type,
                })
            }
            _ => return Ok(Decoded::Ignored),
        };
        Ok(Decoded::Telemetry(telemetry))
    }

    /// The per-message stamp order of an inertial sample (see the module doc).
    fn sample_time(
        &mut self,
        slot: usize,
        time_us: u64,
        message: &'static str,
        field: &'static str,
    ) -> Result<(), TelemetryError> {
        let Some(last) = self.last_sample_us.get_mut(slot) else {
            return Ok(());
        };
        // Reported in the field's unit (ms for the *_boot_ms stamps).
        let unit = if field == "time_boot_ms" { 1_000 } else { 1 };
        let mut prev = last.map(|us| us / unit);
        let r = check_monotonic(&mut prev, time_us / unit, message, field);
        *last = Some(time_us);
        r
    }
}

/// A COMMAND_LONG / COMMAND_INT addressed to the companion of `vehicle` (exactly
/// its system id and component [`COMPANION_COMPONENT_ID`]; broadcasts and commands
/// to the autopilot are not ours), unless we sent it ourselves.
fn companion_command(
    vehicle: u8,
    system_id: u8,
    component_id: u8,
    msg: &MavMessage,
) -> Option<CompanionCommand> {
    let (target, command, param1, command_int) = match msg {
        MavMessage::COMMAND_LONG(m) => (
            (m.target_system, m.target_component),
            m.command,
            m.param1,
            false,
        ),
        MavMessage::COMMAND_INT(m) => (
            (m.target_system, m.target_component),
            m.command,
            m.param1,
            true,
        ),
        _ => return None,
    };
    let ours = (system_id, component_id) == (vehicle, COMPANION_COMPONENT_ID);
    (target == (vehicle, COMPANION_COMPONENT_ID) && !ours).then_some(CompanionCommand {
        system_id,
        component_id,
        command_id: command as u32,
        param1,
        command_int,
    })
}

fn imu_axis(v: f64, message: &'static str, field: &'static str) -> Result<f64, TelemetryError> {
    in_range(v, -IMU_FORCE_MAX_M_S2, IMU_FORCE_MAX_M_S2, message, field)
}

fn highres_imu(m: &dialect::HIGHRES_IMU_DATA) -> Result<ImuRecord, TelemetryError> {
    const M: &str = "HIGHRES_IMU";
    Ok(ImuRecord {
        source: ImuSource::HighresImu,
        time_us: VehicleUs::from_us(m.time_usec),
        specific_force_frd_m_s2: [
            imu_axis(f64::from(m.xacc), M, "xacc")?,
            imu_axis(f64::from(m.yacc), M, "yacc")?,
            imu_axis(f64::from(m.zacc), M, "zacc")?,
        ],
    })
}

/// mG → m/s².
fn milli_g(v: i16, message: &'static str, field: &'static str) -> Result<f64, TelemetryError> {
    imu_axis(f64::from(v) * G0_M_S2 * 1e-3, message, field)
}

fn scaled_imu(m: &dialect::SCALED_IMU_DATA) -> Result<ImuRecord, TelemetryError> {
    const M: &str = "SCALED_IMU";
    Ok(ImuRecord {
        source: ImuSource::ScaledImu,
        time_us: VehicleUs::from_ms(u64::from(m.time_boot_ms)),
        specific_force_frd_m_s2: [
            milli_g(m.xacc, M, "xacc")?,
            milli_g(m.yacc, M, "yacc")?,
            milli_g(m.zacc, M, "zacc")?,
        ],
    })
}

fn raw_imu(m: &dialect::RAW_IMU_DATA) -> Result<ImuRecord, TelemetryError> {
    const M: &str = "RAW_IMU";
    Ok(ImuRecord {
        source: ImuSource::RawImu,
        time_us: VehicleUs::from_us(m.time_usec),
        specific_force_frd_m_s2: [
            milli_g(m.xacc, M, "xacc")?,
            milli_g(m.yacc, M, "yacc")?,
            milli_g(m.zacc, M, "zacc")?,
        ],
    })
}

fn attitude(m: &dialect::ATTITUDE_DATA) -> Result<AttitudeRecord, TelemetryError> {
    const M: &str = "ATTITUDE";
    let angle = |v: f32, field| {
        in_range(
            f64::from(v),
            -2.0 * std::f64::consts::PI,
            2.0 * std::f64::consts::PI,
            M,
            field,
        )
    };
    Ok(AttitudeRecord {
        time_us: VehicleUs::from_ms(u64::from(m.time_boot_ms)),
        roll_rad: angle(m.roll, "roll")?,
        pitch_rad: angle(m.pitch, "pitch")?,
        yaw_rad: angle(m.yaw, "yaw")?,
    })
}

fn scaled_pressure(m: &dialect::SCALED_PRESSURE_DATA) -> Result<BaroRecord, TelemetryError> {
    const M: &str = "SCALED_PRESSURE";
    Ok(BaroRecord {
        time_us: VehicleUs::from_ms(u64::from(m.time_boot_ms)),
        pressure_hpa: in_range(
            f64::from(m.press_abs),
            PRESSURE_MIN_HPA,
            PRESSURE_MAX_HPA,
            M,
            "press_abs",
        )?,
    })
}

/// Update `last` to `current`, reporting a step backwards (once; see the module doc).
fn check_monotonic(
    last: &mut Option<u64>,
    current: u64,
    message: &'static str,
    field: &'static str,
) -> Result<(), TelemetryError> {
    let previous = last.replace(current);
    match previous {
        Some(previous) if current < previous => Err(TelemetryError::TimeWentBackwards {
            message,
            field,
            previous,
            current,
        }),
        _ => Ok(()),
    }
}

fn heartbeat(system_id: u8, component_id: u8, hb: &dialect::HEARTBEAT_DATA) -> Heartbeat {
    let base_mode = hb.base_mode.bits();
    Heartbeat {
        system_id,
        component_id,
        mav_type: hb.mavtype as u8,
        autopilot: hb.autopilot as u8,
        base_mode,
        custom_mode: hb.custom_mode,
        armed: hb
            .base_mode
            .contains(dialect::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
        system_status: SystemStatus::from_mav(hb.system_status),
        mavlink_version: hb.mavlink_version,
    }
}

fn in_range(
    value: f64,
    min: f64,
    max: f64,
    message: &'static str,
    field: &'static str,
) -> Result<f64, TelemetryError> {
    if !value.is_finite() {
        return Err(TelemetryError::NotFinite { message, field });
    }
    if value < min || value > max {
        return Err(TelemetryError::OutOfRange {
            message,
            field,
            value,
            min,
            max,
        });
    }
    Ok(value)
}

fn lat_e7(v: i32, message: &'static str, field: &'static str) -> Result<f64, TelemetryError> {
    in_range(f64::from(v) * 1e-7, -90.0, 90.0, message, field)
}

fn lon_e7(v: i32, message: &'static str, field: &'static str) -> Result<f64, TelemetryError> {
    in_range(f64::from(v) * 1e-7, -180.0, 180.0, message, field)
}

fn alt_mm(v: i32, message: &'static str, field: &'static str) -> Result<f64, TelemetryError> {
    in_range(f64::from(v) * 1e-3, ALT_MIN_M, ALT_MAX_M, message, field)
}

fn speed_cm(v: f64, message: &'static str, field: &'static str) -> Result<f64, TelemetryError> {
    in_range(v * 1e-2, -SPEED_MAX_M_S, SPEED_MAX_M_S, message, field)
}

fn finite(v: f32, message: &'static str, field: &'static str) -> Result<f64, TelemetryError> {
    let v = f64::from(v);
    if v.is_finite() {
        Ok(v)
    } else {
        Err(TelemetryError::NotFinite { message, field })
    }
}

/// Optional u16 with UINT16_MAX meaning unknown, scaled.
fn opt_u16(v: u16, scale: f64) -> Option<f64> {
    (v != u16::MAX).then(|| f64::from(v) * scale)
}

/// Optional MAVLink 2 extension accuracy (mm or 1e-5 deg), 0 meaning not sent.
fn opt_acc(
    v: u32,
    scale: f64,
    message: &'static str,
    field: &'static str,
) -> Result<Option<f64>, TelemetryError> {
    if v == 0 || v == u32::MAX {
        return Ok(None);
    }
    in_range(f64::from(v) * scale, 0.0, ACCURACY_MAX, message, field).map(Some)
}

fn heading_cdeg(v: u16, message: &'static str, field: &'static str) -> Result<f64, TelemetryError> {
    in_range(f64::from(v) * 1e-2, 0.0, 360.0, message, field)
}

fn gps_raw(m: &dialect::GPS_RAW_INT_DATA) -> Result<GpsRaw, TelemetryError> {
    const M: &str = "GPS_RAW_INT";
    let ground_speed_m_s = match opt_u16(m.vel, 1e-2) {
        Some(v) => Some(in_range(v, 0.0, SPEED_MAX_M_S, M, "vel")?),
        None => None,
    };
    let course_deg = match m.cog {
        u16::MAX => None,
        c => Some(heading_cdeg(c, M, "cog")?),
    };
    let alt_ellipsoid_m = match m.alt_ellipsoid {
        0 => None,
        a => Some(alt_mm(a, M, "alt_ellipsoid")?),
    };
    Ok(GpsRaw {
        time_us: VehicleUs::from_us(m.time_usec),
        lat_deg: lat_e7(m.lat, M, "lat")?,
        lon_deg: lon_e7(m.lon, M, "lon")?,
        alt_msl_m: alt_mm(m.alt, M, "alt")?,
        alt_ellipsoid_m,
        hdop: opt_u16(m.eph, 1e-2),
        vdop: opt_u16(m.epv, 1e-2),
        ground_speed_m_s,
        course_deg,
        fix_type: FixType::from_mav(m.fix_type),
        satellites_visible: (m.satellites_visible != u8::MAX).then_some(m.satellites_visible),
        h_acc_m: opt_acc(m.h_acc, 1e-3, M, "h_acc")?,
        v_acc_m: opt_acc(m.v_acc, 1e-3, M, "v_acc")?,
        vel_acc_m_s: opt_acc(m.vel_acc, 1e-3, M, "vel_acc")?,
        hdg_acc_deg: opt_acc(m.hdg_acc, 1e-5, M, "hdg_acc")?,
    })
}

fn global_position(
    m: &dialect::GLOBAL_POSITION_INT_DATA,
) -> Result<GlobalPosition, TelemetryError> {
    const M: &str = "GLOBAL_POSITION_INT";
    let heading_deg = match m.hdg {
        u16::MAX => None,
        h => Some(heading_cdeg(h, M, "hdg")?),
    };
    Ok(GlobalPosition {
        time_boot_ms: m.time_boot_ms,
        lat_deg: lat_e7(m.lat, M, "lat")?,
        lon_deg: lon_e7(m.lon, M, "lon")?,
        alt_msl_m: alt_mm(m.alt, M, "alt")?,
        relative_alt_m: in_range(
            f64::from(m.relative_alt) * 1e-3,
            ALT_MIN_M - ALT_MAX_M,
            ALT_MAX_M - ALT_MIN_M,
            M,
            "relative_alt",
        )?,
        vn_m_s: speed_cm(f64::from(m.vx), M, "vx")?,
        ve_m_s: speed_cm(f64::from(m.vy), M, "vy")?,
        vd_m_s: speed_cm(f64::from(m.vz), M, "vz")?,
        heading_deg,
    })
}

fn adsb_vehicle(m: &dialect::ADSB_VEHICLE_DATA) -> Result<AdsbVehicle, TelemetryError> {
    const M: &str = "ADSB_VEHICLE";
    let callsign = String::from_utf8_lossy(&m.callsign[..])
        .trim_matches(|c: char| c == '\0' || c.is_whitespace())
        .to_owned();
    Ok(AdsbVehicle {
        icao_address: m.ICAO_address,
        lat_deg: lat_e7(m.lat, M, "lat")?,
        lon_deg: lon_e7(m.lon, M, "lon")?,
        altitude_m: alt_mm(m.altitude, M, "altitude")?,
        altitude_geometric: matches!(
            m.altitude_type,
            dialect::AdsbAltitudeType::ADSB_ALTITUDE_TYPE_GEOMETRIC
        ),
        heading_deg: heading_cdeg(m.heading, M, "heading")?,
        hor_velocity_m_s: in_range(
            f64::from(m.hor_velocity) * 1e-2,
            0.0,
            SPEED_MAX_M_S,
            M,
            "hor_velocity",
        )?,
        ver_velocity_m_s: speed_cm(f64::from(m.ver_velocity), M, "ver_velocity")?,
        flags: m.flags.bits(),
        callsign,
        squawk: m.squawk,
        tslc_s: m.tslc,
    })
}

fn home_position(m: &dialect::HOME_POSITION_DATA) -> Result<HomePosition, TelemetryError> {
    const M: &str = "HOME_POSITION";
    let local = |v: f32, field| in_range(f64::from(v), -ACCURACY_MAX, ACCURACY_MAX, M, field);
    Ok(HomePosition {
        lat_deg: lat_e7(m.latitude, M, "latitude")?,
        lon_deg: lon_e7(m.longitude, M, "longitude")?,
        alt_msl_m: alt_mm(m.altitude, M, "altitude")?,
        local_ned_m: [local(m.x, "x")?, local(m.y, "y")?, local(m.z, "z")?],
        time_us: VehicleUs::from_us(m.time_usec),
    })
}

fn sim_state(m: &dialect::SIM_STATE_DATA) -> Result<SimState, TelemetryError> {
    const M: &str = "SIM_STATE";
    // The *_int fields (degE7) are preferred when non-zero (MAVLink definition).
    let lat_deg = if m.lat_int != 0 {
        lat_e7(m.lat_int, M, "lat_int")?
    } else {
        in_range(finite(m.lat, M, "lat")?, -90.0, 90.0, M, "lat")?
    };
    let lon_deg = if m.lon_int != 0 {
        lon_e7(m.lon_int, M, "lon_int")?
    } else {
        in_range(finite(m.lon, M, "lon")?, -180.0, 180.0, M, "lon")?
    };
    let speed = |v: f32, field| in_range(f64::from(v), -SPEED_MAX_M_S, SPEED_MAX_M_S, M, field);
    let angle = |v: f32, field| {
        in_range(
            f64::from(v),
            -2.0 * std::f64::consts::PI,
            2.0 * std::f64::consts::PI,
            M,
            field,
        )
    };
    Ok(SimState {
        lat_deg,
        lon_deg,
        alt_m: in_range(f64::from(m.alt), ALT_MIN_M, ALT_MAX_M, M, "alt")?,
        vn_m_s: speed(m.vn, "vn")?,
        ve_m_s: speed(m.ve, "ve")?,
        vd_m_s: speed(m.vd, "vd")?,
        roll_rad: angle(m.roll, "roll")?,
        pitch_rad: angle(m.pitch, "pitch")?,
        yaw_rad: angle(m.yaw, "yaw")?,
    })
}

fn ekf_status(m: &dialect::EKF_STATUS_REPORT_DATA) -> Result<EkfStatus, TelemetryError> {
    const M: &str = "EKF_STATUS_REPORT";
    let var = |v: f32, field| in_range(f64::from(v), 0.0, ACCURACY_MAX, M, field);
    Ok(EkfStatus {
        flags: m.flags.bits(),
        velocity_variance: var(m.velocity_variance, "velocity_variance")?,
        pos_horiz_variance: var(m.pos_horiz_variance, "pos_horiz_variance")?,
        pos_vert_variance: var(m.pos_vert_variance, "pos_vert_variance")?,
        compass_variance: var(m.compass_variance, "compass_variance")?,
        terrain_alt_variance: var(m.terrain_alt_variance, "terrain_alt_variance")?,
    })
}

impl FixType {
    fn from_mav(f: dialect::GpsFixType) -> Self {
        use dialect::GpsFixType as F;
        match f {
            F::GPS_FIX_TYPE_NO_GPS => Self::NoGps,
            F::GPS_FIX_TYPE_NO_FIX => Self::NoFix,
            F::GPS_FIX_TYPE_2D_FIX => Self::Fix2d,
            F::GPS_FIX_TYPE_3D_FIX => Self::Fix3d,
            F::GPS_FIX_TYPE_DGPS => Self::Dgps,
            F::GPS_FIX_TYPE_RTK_FLOAT => Self::RtkFloat,
            F::GPS_FIX_TYPE_RTK_FIXED => Self::RtkFixed,
            F::GPS_FIX_TYPE_STATIC => Self::Static,
            F::GPS_FIX_TYPE_PPP => Self::Ppp,
        }
    }
}

impl CommandResult {
    pub(crate) fn from_mav(r: dialect::MavResult) -> Self {
        use dialect::MavResult as R;
        match r {
            R::MAV_RESULT_ACCEPTED => Self::Accepted,
            R::MAV_RESULT_TEMPORARILY_REJECTED => Self::TemporarilyRejected,
            R::MAV_RESULT_DENIED => Self::Denied,
            R::MAV_RESULT_UNSUPPORTED => Self::Unsupported,
            R::MAV_RESULT_FAILED => Self::Failed,
            R::MAV_RESULT_IN_PROGRESS => Self::InProgress,
            R::MAV_RESULT_CANCELLED => Self::Cancelled,
            R::MAV_RESULT_COMMAND_LONG_ONLY => Self::CommandLongOnly,
            R::MAV_RESULT_COMMAND_INT_ONLY => Self::CommandIntOnly,
            R::MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME => Self::UnsupportedFrame,
            R::MAV_RESULT_NOT_IN_CONTROL => Self::NotInControl,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::MavMessage;
    use crate::link::vocab::CopterMode;
    use dialect::*;

    fn hdr(system_id: u32, component_id: u8) -> MavHeader {
        MavHeader {
            system_id,
            component_id,
            sequence: 0,
        }
    }

    fn autopilot_heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 4,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn gps(time_usec: u64, lat: i32) -> MavMessage {
        MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
            time_usec,
            lat,
            lon: 1_234_567_890,
            alt: 100_500,
            eph: 120,
            epv: u16::MAX,
            vel: 550,
            cog: 9_000,
            fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
            satellites_visible: 11,
            h_acc: 1_500,
            ..GPS_RAW_INT_DATA::DEFAULT
        })
    }

    fn locked() -> TelemetryDecoder {
        TelemetryDecoder::new(TargetSystem::Fixed(1))
    }

    #[test]
    fn gps_raw_converts_units_and_sentinels() {
        let mut d = locked();
        let Ok(Decoded::Telemetry(Telemetry::GpsRaw(f))) =
            d.decode(&hdr(1, 1), &gps(10, 473_977_420))
        else {
            panic!("expected a fix");
        };
        assert!((f.lat_deg - 47.397742).abs() < 1e-9);
        assert!((f.lon_deg - 123.456789).abs() < 1e-9);
        assert!((f.alt_msl_m - 100.5).abs() < 1e-9);
        assert_eq!(f.hdop, Some(1.2));
        assert_eq!(f.vdop, None);
        assert_eq!(f.ground_speed_m_s, Some(5.5));
        assert_eq!(f.course_deg, Some(90.0));
        assert_eq!(f.h_acc_m, Some(1.5));
        assert_eq!(f.v_acc_m, None);
        assert_eq!(f.fix_type, FixType::Fix3d);
        assert!(f.fix_type.is_3d());
        assert_eq!(f.satellites_visible, Some(11));
    }

    #[test]
    fn latitude_beyond_ninety_degrees_is_rejected() {
        let mut d = locked();
        let err = d.decode(&hdr(1, 1), &gps(10, 900_000_001));
        assert!(matches!(
            err,
            Err(TelemetryError::OutOfRange { field: "lat", .. })
        ));
        assert_eq!(d.stats().rejected.get("out_of_range"), Some(&1));
    }

    #[test]
    fn absurd_altitude_and_nan_are_rejected() {
        let mut d = locked();
        let mut m = GPS_RAW_INT_DATA {
            alt: 90_000_000,
            ..GPS_RAW_INT_DATA::DEFAULT
        };
        assert!(matches!(
            d.decode(&hdr(1, 1), &MavMessage::GPS_RAW_INT(m.clone())),
            Err(TelemetryError::OutOfRange { field: "alt", .. })
        ));
        m.alt = 0;
        assert!(d.decode(&hdr(1, 1), &MavMessage::GPS_RAW_INT(m)).is_ok());
        let sim = SIM_STATE_DATA {
            vn: f32::NAN,
            ..SIM_STATE_DATA::DEFAULT
        };
        assert!(matches!(
            d.decode(&hdr(1, 1), &MavMessage::SIM_STATE(sim)),
            Err(TelemetryError::NotFinite { field: "vn", .. })
        ));
        let ekf = EKF_STATUS_REPORT_DATA {
            pos_horiz_variance: -1.0,
            ..EKF_STATUS_REPORT_DATA::DEFAULT
        };
        assert!(
            d.decode(&hdr(1, 1), &MavMessage::EKF_STATUS_REPORT(ekf))
                .is_err()
        );
    }

    #[test]
    fn time_going_backwards_is_reported_once() {
        let mut d = locked();
        // GPS_RAW_INT's stamps are the daemon clock's to judge: never rejected here.
        assert!(d.decode(&hdr(1, 1), &gps(2_000, 0)).is_ok());
        assert!(d.decode(&hdr(1, 1), &gps(u64::MAX, 0)).is_ok());
        assert!(d.decode(&hdr(1, 1), &gps(1_000, 0)).is_ok());
        assert!(d.decode(&hdr(1, 1), &gps(0, 0)).is_ok());

        let gp = |t| {
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms: t,
                ..GLOBAL_POSITION_INT_DATA::DEFAULT
            })
        };
        assert!(d.decode(&hdr(1, 1), &gp(500)).is_ok());
        assert!(d.decode(&hdr(1, 1), &gp(499)).is_err());
        assert!(d.decode(&hdr(1, 1), &gp(600)).is_ok());
    }

    #[test]
    fn other_systems_are_filtered_and_first_autopilot_locks() {
        let mut d = TelemetryDecoder::new(TargetSystem::FirstAutopilot);
        // A GCS heartbeat does not lock the target.
        let gcs = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..HEARTBEAT_DATA::DEFAULT
        });
        assert_eq!(
            d.decode(&hdr(255, 190), &gcs),
            Ok(Decoded::OtherSystem { system_id: 255 })
        );
        assert_eq!(d.target_system(), None);
        let Ok(Decoded::Telemetry(Telemetry::Heartbeat(hb))) =
            d.decode(&hdr(7, 1), &autopilot_heartbeat())
        else {
            panic!("expected a heartbeat");
        };
        assert!(hb.armed && hb.is_autopilot());
        assert_eq!(hb.custom_mode, 4);
        assert_eq!(hb.copter_mode(), Some(CopterMode::Guided));
        assert_eq!(hb.system_status, SystemStatus::Active);
        assert_eq!(d.target_system(), Some(7));
        assert_eq!(
            d.decode(&hdr(8, 1), &gps(1, 0)),
            Ok(Decoded::OtherSystem { system_id: 8 })
        );
        assert!(matches!(
            d.decode(&hdr(7, 1), &gps(1, 0)),
            Ok(Decoded::Telemetry(Telemetry::GpsRaw(_)))
        ));
        assert_eq!(
            d.decode(
                &hdr(7, 1),
                &MavMessage::SYS_STATUS(SYS_STATUS_DATA::DEFAULT)
            ),
            Ok(Decoded::Ignored)
        );
        assert_eq!(d.stats().other_system, 2);
        assert_eq!(d.stats().ignored, 1);
        assert_eq!(d.stats().messages.get("HEARTBEAT"), Some(&2));
    }

    #[test]
    fn only_the_autopilot_heartbeat_is_liveness_and_our_frames_are_ignored() {
        let mut d = locked();
        let camera = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_CAMERA,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..HEARTBEAT_DATA::DEFAULT
        });
        assert_eq!(d.decode(&hdr(1, 100), &camera), Ok(Decoded::Ignored));
        assert_eq!(d.decode(&hdr(1, 191), &gps(5, 0)), Ok(Decoded::Ignored));
        assert!(matches!(
            d.decode(&hdr(1, 1), &autopilot_heartbeat()),
            Ok(Decoded::Telemetry(Telemetry::Heartbeat(_)))
        ));
    }

    #[test]
    fn adsb_and_ack_convert() {
        let mut d = locked();
        let adsb = ADSB_VEHICLE_DATA {
            ICAO_address: 0xABCDEF,
            lat: 100_000_000,
            lon: -200_000_000,
            altitude: 150_000,
            heading: 27_000,
            hor_velocity: 1_250,
            ver_velocity: -50,
            flags: AdsbFlags::ADSB_FLAGS_VALID_COORDS | AdsbFlags::ADSB_FLAGS_VALID_VELOCITY,
            callsign: "OBST1".into(),
            ..ADSB_VEHICLE_DATA::DEFAULT
        };
        let Ok(Decoded::Telemetry(Telemetry::AdsbVehicle(a))) =
            d.decode(&hdr(1, 1), &MavMessage::ADSB_VEHICLE(adsb))
        else {
            panic!("expected adsb");
        };
        assert_eq!(a.icao_address, 0xABCDEF);
        assert!((a.lon_deg + 20.0).abs() < 1e-12);
        assert_eq!(a.heading_deg, 270.0);
        assert_eq!(a.hor_velocity_m_s, 12.5);
        assert_eq!(a.ver_velocity_m_s, -0.5);
        assert_eq!(a.callsign, "OBST1");
        assert!(a.coords_valid() && a.velocity_valid() && !a.heading_valid());

        let ack = COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_SET_EKF_SOURCE_SET,
            result: MavResult::MAV_RESULT_DENIED,
            target_system: 1,
            target_component: 191,
            ..COMMAND_ACK_DATA::DEFAULT
        };
        let Ok(Decoded::Telemetry(Telemetry::CommandAck(a))) =
            d.decode(&hdr(1, 1), &MavMessage::COMMAND_ACK(ack))
        else {
            panic!("expected ack");
        };
        assert_eq!(a.command_id, 42007);
        assert_eq!(a.result, CommandResult::Denied);
        assert_eq!(a.target_component, 191);
    }

    /// The message through the wire in `version` and back (what a link or a tlog hands on).
    fn wire(version: crate::link::MavlinkVersion, msg: &MavMessage) -> (MavHeader, MavMessage) {
        let bytes = crate::link::encode::frame_bytes(hdr(1, 1), version, msg).unwrap();
        mavlink::MavlinkReader::new(&bytes[..])
            .read_any_message::<MavMessage>()
            .unwrap()
    }

    fn imu_messages(t_ms: u32) -> [MavMessage; 5] {
        [
            MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: u64::from(t_ms) * 1_000,
                xacc: 0.5,
                yacc: -0.25,
                zacc: -9.80665,
                abs_pressure: 1_000.0,
                ..HIGHRES_IMU_DATA::DEFAULT
            }),
            MavMessage::SCALED_IMU(SCALED_IMU_DATA {
                time_boot_ms: t_ms,
                xacc: 51,
                yacc: -25,
                zacc: -1_000,
                ..SCALED_IMU_DATA::DEFAULT
            }),
            MavMessage::RAW_IMU(RAW_IMU_DATA {
                time_usec: u64::from(t_ms) * 1_000,
                xacc: 51,
                yacc: -25,
                zacc: -1_000,
                ..RAW_IMU_DATA::DEFAULT
            }),
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: t_ms,
                roll: 0.1,
                pitch: -0.2,
                yaw: 3.0,
                ..ATTITUDE_DATA::DEFAULT
            }),
            MavMessage::SCALED_PRESSURE(SCALED_PRESSURE_DATA {
                time_boot_ms: t_ms,
                press_abs: 1_001.5,
                ..SCALED_PRESSURE_DATA::DEFAULT
            }),
        ]
    }

    #[test]
    fn inertial_messages_convert_over_mavlink_1_and_2() {
        use crate::link::MavlinkVersion;
        for version in [MavlinkVersion::V1, MavlinkVersion::V2] {
            let mut d = locked();
            let decoded: Vec<Telemetry> = imu_messages(1_500)
                .iter()
                .map(|m| {
                    let (h, m) = wire(version, m);
                    match d.decode(&h, &m) {
                        Ok(Decoded::Telemetry(t)) => t,
                        other => panic!("{version:?}: {other:?}"),
                    }
                })
                .collect();
            let Telemetry::Imu(hi) = decoded[0] else {
                panic!("{:?}", decoded[0])
            };
            assert_eq!(hi.source, ImuSource::HighresImu);
            assert_eq!(hi.time_us, VehicleUs::from_us(1_500_000));
            assert!((hi.specific_force_frd_m_s2[0] - 0.5).abs() < 1e-6);
            assert!((hi.specific_force_frd_m_s2[2] + 9.80665).abs() < 1e-5);
            for (k, source) in [(1, ImuSource::ScaledImu), (2, ImuSource::RawImu)] {
                let Telemetry::Imu(r) = decoded[k] else {
                    panic!("{:?}", decoded[k])
                };
                assert_eq!(
                    (r.source, r.time_us),
                    (source, VehicleUs::from_us(1_500_000))
                );
                // mG: 51 mG, -25 mG, -1000 mG.
                let want = [0.051 * G0_M_S2, -0.025 * G0_M_S2, -G0_M_S2];
                for (a, b) in r.specific_force_frd_m_s2.iter().zip(want) {
                    assert!((a - b).abs() < 1e-12, "{source:?} {a} {b}");
                }
            }
            let Telemetry::Attitude(a) = decoded[3] else {
                panic!("{:?}", decoded[3])
            };
            assert_eq!(a.time_us, VehicleUs::from_us(1_500_000));
            assert!((a.roll_rad - 0.1).abs() < 1e-6 && (a.yaw_rad - 3.0).abs() < 1e-6);
            let Telemetry::Baro(b) = decoded[4] else {
                panic!("{:?}", decoded[4])
            };
            assert_eq!(b.time_us, VehicleUs::from_us(1_500_000));
            assert!((b.pressure_hpa - 1_001.5).abs() < 1e-4);
            for kind in [
                "highres_imu",
                "scaled_imu",
                "raw_imu",
                "attitude",
                "scaled_pressure",
            ] {
                assert_eq!(d.stats().telemetry.get(kind), Some(&1), "{kind}");
            }
        }
    }

    #[test]
    fn bad_inertial_samples_are_rejected_and_counted() {
        let mut d = locked();
        let bad = [
            MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                xacc: f32::NAN,
                ..HIGHRES_IMU_DATA::DEFAULT
            }),
            MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                zacc: f32::INFINITY,
                ..HIGHRES_IMU_DATA::DEFAULT
            }),
            // 17 g.
            MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                yacc: 17.0 * 9.80665,
                ..HIGHRES_IMU_DATA::DEFAULT
            }),
            MavMessage::SCALED_IMU(SCALED_IMU_DATA {
                xacc: -16_001,
                ..SCALED_IMU_DATA::DEFAULT
            }),
            MavMessage::RAW_IMU(RAW_IMU_DATA {
                zacc: i16::MAX,
                ..RAW_IMU_DATA::DEFAULT
            }),
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                pitch: f32::NAN,
                ..ATTITUDE_DATA::DEFAULT
            }),
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                yaw: 100.0,
                ..ATTITUDE_DATA::DEFAULT
            }),
            MavMessage::SCALED_PRESSURE(SCALED_PRESSURE_DATA {
                press_abs: 250.0,
                ..SCALED_PRESSURE_DATA::DEFAULT
            }),
            MavMessage::SCALED_PRESSURE(SCALED_PRESSURE_DATA {
                press_abs: 1_200.0,
                ..SCALED_PRESSURE_DATA::DEFAULT
            }),
            MavMessage::SCALED_PRESSURE(SCALED_PRESSURE_DATA {
                press_abs: f32::NAN,
                ..SCALED_PRESSURE_DATA::DEFAULT
            }),
        ];
        for m in &bad {
            assert!(d.decode(&hdr(1, 1), m).is_err(), "{m:?}");
        }
        assert_eq!(d.stats().rejected.get("not_finite"), Some(&4));
        assert_eq!(d.stats().rejected.get("out_of_range"), Some(&6));
        assert!(d.stats().telemetry.is_empty());
        // 16 g exactly is a sample.
        let edge = MavMessage::SCALED_IMU(SCALED_IMU_DATA {
            xacc: 16_000,
            ..SCALED_IMU_DATA::DEFAULT
        });
        assert!(d.decode(&hdr(1, 1), &edge).is_ok());
    }

    #[test]
    fn inertial_time_going_backwards_is_rejected_per_message() {
        let mut d = locked();
        let [hi, scaled, raw, att, baro] = imu_messages(2_000);
        let [hi_early, scaled_early, raw_early, att_early, baro_early] = imu_messages(1_000);
        for m in [&hi, &scaled, &raw, &att, &baro] {
            assert!(d.decode(&hdr(1, 1), m).is_ok());
        }
        // Each stream is judged on its own: an earlier ATTITUDE after a later
        // HIGHRES_IMU is not "backwards" by itself, but each is after its own.
        for m in [
            &hi_early,
            &scaled_early,
            &raw_early,
            &att_early,
            &baro_early,
        ] {
            assert!(
                matches!(
                    d.decode(&hdr(1, 1), m),
                    Err(TelemetryError::TimeWentBackwards { .. })
                ),
                "{m:?}"
            );
        }
        assert_eq!(d.stats().rejected.get("time_went_backwards"), Some(&5));
        // Reported once: the reference restarts (a reboot), the next sample passes.
        let [hi_next, ..] = imu_messages(1_020);
        assert!(d.decode(&hdr(1, 1), &hi_next).is_ok());
        // Same stamp twice is not backwards (the daemon's clock calls it a repeat).
        assert!(d.decode(&hdr(1, 1), &hi_next).is_ok());
    }

    /// A GCS's command through the wire (MAVLink 1 and 2) as the autopilot routes it.
    fn wire_from(
        header: MavHeader,
        version: crate::link::MavlinkVersion,
        msg: &MavMessage,
    ) -> (MavHeader, MavMessage) {
        let bytes = crate::link::encode::frame_bytes(header, version, msg).unwrap();
        mavlink::MavlinkReader::new(&bytes[..])
            .read_any_message::<MavMessage>()
            .unwrap()
    }

    #[test]
    fn a_command_to_the_companion_decodes_from_any_sender_and_its_ack_round_trips() {
        use crate::link::vocab::{Command, CompanionCommand, Target};
        let gcs = hdr(255, 190);
        let resume = Command::SetEkfSourceSet { set: 1 };
        let to = |system_id, component_id| Target {
            system_id,
            component_id,
        };
        let long = crate::link::encode::command_long(to(1, 191), &resume, 0);
        let int = MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            command: MavCmd::MAV_CMD_SET_EKF_SOURCE_SET,
            param1: 1.0,
            target_system: 1,
            target_component: 191,
            ..COMMAND_INT_DATA::DEFAULT
        });
        for version in [
            crate::link::MavlinkVersion::V1,
            crate::link::MavlinkVersion::V2,
        ] {
            let mut d = locked();
            for (msg, command_int) in [(&long, false), (&int, true)] {
                let (h, m) = wire_from(gcs, version, msg);
                let Ok(Decoded::Telemetry(Telemetry::CompanionCommand(c))) = d.decode(&h, &m)
                else {
                    panic!("{version:?}: not a companion command");
                };
                assert_eq!(
                    c,
                    CompanionCommand {
                        system_id: 255,
                        component_id: 190,
                        command_id: 42_007,
                        param1: 1.0,
                        command_int,
                    }
                );
                assert!(c.is_resume_gnss());
                assert_eq!(c.sender(), to(255, 190));
            }
            // To the autopilot, to another system, broadcast: not ours (and the
            // GCS is not the vehicle: another system's traffic, as before).
            for target in [to(1, 1), to(2, 191), to(0, 0), to(1, 0)] {
                let m = crate::link::encode::command_long(target, &resume, 0);
                let (h, m) = wire_from(gcs, version, &m);
                assert!(
                    matches!(
                        d.decode(&h, &m),
                        Ok(Decoded::OtherSystem { system_id: 255 })
                    ),
                    "{target:?}"
                );
                let (h, m) = wire_from(hdr(1, 1), version, &m);
                assert_eq!(d.decode(&h, &m), Ok(Decoded::Ignored), "{target:?}");
            }
            // Our own command (a `--record` tlog holds both directions) is not one.
            let (h, m) = wire_from(hdr(1, 191), version, &long);
            assert_eq!(d.decode(&h, &m), Ok(Decoded::Ignored));
            // Another source set, another command: decoded, not a resume.
            let set2 = crate::link::encode::command_long(
                to(1, 191),
                &Command::SetEkfSourceSet { set: 2 },
                0,
            );
            let (h, m) = wire_from(gcs, version, &set2);
            let Ok(Decoded::Telemetry(Telemetry::CompanionCommand(c))) = d.decode(&h, &m) else {
                panic!("not a companion command");
            };
            assert!(!c.is_resume_gnss());
            assert_eq!(d.stats().telemetry.get("companion_command"), Some(&3));
        }
        // Before the vehicle is known nothing is addressed to us.
        let mut d = TelemetryDecoder::new(TargetSystem::FirstAutopilot);
        let (h, m) = wire_from(gcs, crate::link::MavlinkVersion::V2, &long);
        assert!(matches!(d.decode(&h, &m), Ok(Decoded::OtherSystem { .. })));
        // The answer, to the sender, decodes as the COMMAND_ACK it is.
        for result in [
            CommandResult::Accepted,
            CommandResult::Denied,
            CommandResult::Unsupported,
        ] {
            let ack = crate::link::encode::command_ack(to(255, 190), 42_007, result);
            let (h, m) = wire_from(hdr(1, 1), crate::link::MavlinkVersion::V2, &ack);
            let Ok(Decoded::Telemetry(Telemetry::CommandAck(a))) = locked().decode(&h, &m) else {
                panic!("not an ack");
            };
            assert_eq!(
                (a.command_id, a.result, a.target_system, a.target_component),
                (42_007, result, 255, 190)
            );
        }
        let ack = crate::link::encode::command_ack(to(255, 190), 511, CommandResult::Unsupported);
        let MavMessage::COMMAND_ACK(a) = ack else {
            panic!("not an ack")
        };
        assert_eq!(
            a.command,
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            "any id echoed"
        );
    }
}
