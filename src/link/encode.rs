//! Builders for everything the companion sends (README, "The companion daemon"), each with an explicit
//! header: our system id is the vehicle's, our component id is
//! [`super::vocab::COMPANION_COMPONENT_ID`] (191, MAV_COMP_ID_ONBOARD_COMPUTER) — never the crate's
//! default 255/0 (a ground station's).
//!
//! Every field is set explicitly: the generated `Default` of a bitflags type is its
//! first flag, not empty (a default HEARTBEAT claims MAV_MODE_FLAG_SAFETY_ARMED), so
//! nothing here spreads `..Default::default()` over a flag or enum field that matters.
//!
//! Commands are described by the mavlink-free [`Command`] so that the command protocol
//! ([`super::command`]) and the response policy never touch MAVLink types; they become
//! COMMAND_LONG only in [`command_long`].

use mavlink::MavlinkVersion;
use thiserror::Error;

use super::vocab::{
    Command, CommandResult, ExternalNavNed, Identity, OdometryFrames, Severity, SpoofingState,
    SystemStatus, Target,
};
use super::{MavHeader, MavMessage, dialect};

/// STATUSTEXT carries at most this many bytes of text per chunk.
pub const STATUSTEXT_CHUNK_BYTES: usize = 50;
/// NAMED_VALUE_FLOAT names are at most this many bytes.
pub const NAMED_VALUE_NAME_BYTES: usize = 10;
/// A long STATUSTEXT is split into at most this many chunks.
pub const STATUSTEXT_MAX_CHUNKS: usize = 4;
/// Largest velocity setpoint accepted per axis (m/s).
pub const SETPOINT_SPEED_MAX_M_S: f64 = 50.0;

/// Why an outgoing message could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EncodeError {
    /// A float argument is NaN or infinite.
    #[error("{field} is not finite")]
    NotFinite {
        /// Argument name.
        field: &'static str,
    },
    /// A float argument is out of range.
    #[error("{field} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// Argument name.
        field: &'static str,
        /// The value.
        value: f64,
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// A NAMED_VALUE_FLOAT name longer than 10 bytes or not ASCII.
    #[error("named value name {name:?} must be 1 to 10 ASCII bytes")]
    BadName {
        /// The name.
        name: String,
    },
    /// A parameter name longer than 16 bytes, empty or not ASCII.
    #[error("parameter name {name:?} must be 1 to 16 ASCII bytes")]
    BadParamName {
        /// The name.
        name: String,
    },
    /// A STATUSTEXT longer than [`STATUSTEXT_MAX_CHUNKS`] chunks.
    #[error("status text of {bytes} bytes is longer than {max} bytes")]
    TextTooLong {
        /// Its length in bytes.
        bytes: usize,
        /// The maximum.
        max: usize,
    },
    /// A MAVLink 1 frame was asked for a MAVLink 2 only message.
    #[error("message {name} exists only in MAVLink 2")]
    Mavlink2Only {
        /// Message name.
        name: &'static str,
    },
}

/// HEARTBEAT of the companion: MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID,
/// base_mode explicitly empty (not armed), custom_mode 0, MAV_STATE_ACTIVE.
#[must_use]
pub fn heartbeat() -> MavMessage {
    heartbeat_with_status(SystemStatus::Active)
}

/// [`heartbeat`] with another MAV_STATE (e.g. `Critical` while the monitor is degraded).
#[must_use]
pub fn heartbeat_with_status(status: SystemStatus) -> MavMessage {
    use dialect::MavState as S;
    MavMessage::HEARTBEAT(dialect::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: dialect::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: dialect::MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: dialect::MavModeFlag::empty(),
        system_status: match status {
            SystemStatus::Uninit => S::MAV_STATE_UNINIT,
            SystemStatus::Boot => S::MAV_STATE_BOOT,
            SystemStatus::Calibrating => S::MAV_STATE_CALIBRATING,
            SystemStatus::Standby => S::MAV_STATE_STANDBY,
            SystemStatus::Active => S::MAV_STATE_ACTIVE,
            SystemStatus::Critical => S::MAV_STATE_CRITICAL,
            SystemStatus::Emergency => S::MAV_STATE_EMERGENCY,
            SystemStatus::Poweroff => S::MAV_STATE_POWEROFF,
            SystemStatus::FlightTermination => S::MAV_STATE_FLIGHT_TERMINATION,
        },
        mavlink_version: 3,
    })
}

/// COMMAND_LONG for `command` to `target`; `confirmation` is 0 on the first
/// transmission and incremented on each resend (MAVLink command protocol).
#[must_use]
pub fn command_long(target: Target, command: &Command, confirmation: u8) -> MavMessage {
    let [param1, param2, param3, param4, param5, param6, param7] = command.params();
    MavMessage::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
        param1,
        param2,
        param3,
        param4,
        param5,
        param6,
        param7,
        command: command.mav_cmd(),
        target_system: target.system_id,
        target_component: target.component_id,
        confirmation,
    })
}

/// MAV_RESULT of a command's `result` (the one mapping from the vocabulary's
/// [`CommandResult`] to the dialect's enum).
#[must_use]
pub fn mav_result(result: CommandResult) -> dialect::MavResult {
    use dialect::MavResult as R;
    match result {
        CommandResult::Accepted => R::MAV_RESULT_ACCEPTED,
        CommandResult::TemporarilyRejected => R::MAV_RESULT_TEMPORARILY_REJECTED,
        CommandResult::Denied => R::MAV_RESULT_DENIED,
        CommandResult::Unsupported => R::MAV_RESULT_UNSUPPORTED,
        CommandResult::Failed => R::MAV_RESULT_FAILED,
        CommandResult::InProgress => R::MAV_RESULT_IN_PROGRESS,
        CommandResult::Cancelled => R::MAV_RESULT_CANCELLED,
        CommandResult::CommandLongOnly => R::MAV_RESULT_COMMAND_LONG_ONLY,
        CommandResult::CommandIntOnly => R::MAV_RESULT_COMMAND_INT_ONLY,
        CommandResult::UnsupportedFrame => R::MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME,
        CommandResult::NotInControl => R::MAV_RESULT_NOT_IN_CONTROL,
    }
}

/// COMMAND_ACK answering `command_id` with `result`, addressed to `to` (the sender of
/// the command). A command id the dialect does not know cannot have been received
/// (the codec drops it), so it is answered as the dialect's default command.
#[must_use]
pub fn command_ack(to: Target, command_id: u32, result: CommandResult) -> MavMessage {
    MavMessage::COMMAND_ACK(dialect::COMMAND_ACK_DATA {
        command: num_traits::FromPrimitive::from_u32(command_id).unwrap_or_default(),
        result: mav_result(result),
        progress: 0,
        result_param2: 0,
        target_system: to.system_id,
        target_component: to.component_id,
    })
}

/// TIMESYNC answering a request of `to` (the requester): `tc1_ns` = our time (ns),
/// `ts1_ns` = the request's own stamp, mirrored (MAVLink common.xml, TIMESYNC).
#[must_use]
pub fn timesync_response(to: Target, tc1_ns: i64, ts1_ns: i64) -> MavMessage {
    MavMessage::TIMESYNC(dialect::TIMESYNC_DATA {
        tc1: tc1_ns,
        ts1: ts1_ns,
        target_system: to.system_id,
        target_component: to.component_id,
    })
}

impl Severity {
    fn mav(self) -> dialect::MavSeverity {
        use dialect::MavSeverity as S;
        match self {
            Self::Emergency => S::MAV_SEVERITY_EMERGENCY,
            Self::Alert => S::MAV_SEVERITY_ALERT,
            Self::Critical => S::MAV_SEVERITY_CRITICAL,
            Self::Error => S::MAV_SEVERITY_ERROR,
            Self::Warning => S::MAV_SEVERITY_WARNING,
            Self::Notice => S::MAV_SEVERITY_NOTICE,
            Self::Info => S::MAV_SEVERITY_INFO,
            Self::Debug => S::MAV_SEVERITY_DEBUG,
        }
    }
}

/// STATUSTEXT frames for `text`: one frame (id 0) when it fits in 50 bytes, else up
/// to [`STATUSTEXT_MAX_CHUNKS`] chunks sharing the non-zero `id` with `chunk_seq`
/// 0, 1, … (split at UTF-8 character boundaries).
///
/// # Errors
/// [`EncodeError::TextTooLong`] when the text needs more chunks.
pub fn statustext(severity: Severity, text: &str, id: u16) -> Result<Vec<MavMessage>, EncodeError> {
    let max = STATUSTEXT_CHUNK_BYTES * STATUSTEXT_MAX_CHUNKS;
    if text.len() > max {
        return Err(EncodeError::TextTooLong {
            bytes: text.len(),
            max,
        });
    }
    let mut chunks: Vec<&str> = Vec::new();
    let mut rest = text;
    while rest.len() > STATUSTEXT_CHUNK_BYTES {
        let mut cut = STATUSTEXT_CHUNK_BYTES;
        while !rest.is_char_boundary(cut) {
            cut -= 1;
        }
        let (head, tail) = rest.split_at(cut);
        chunks.push(head);
        rest = tail;
    }
    chunks.push(rest);
    if chunks.len() > STATUSTEXT_MAX_CHUNKS {
        return Err(EncodeError::TextTooLong {
            bytes: text.len(),
            max,
        });
    }
    let single = chunks.len() == 1;
    Ok(chunks
        .into_iter()
        .enumerate()
        .map(|(i, chunk)| {
            let mut data = [0u8; STATUSTEXT_CHUNK_BYTES];
            data[..chunk.len()].copy_from_slice(chunk.as_bytes());
            MavMessage::STATUSTEXT(dialect::STATUSTEXT_DATA {
                severity: severity.mav(),
                text: data.into(),
                id: if single { 0 } else { id.max(1) },
                chunk_seq: u8::try_from(i).unwrap_or(u8::MAX),
            })
        })
        .collect())
}

/// GNSS_INTEGRITY for receiver `receiver_id` reporting `spoofing`; everything this
/// monitor does not assess is sent as unknown (255 / UINT16_MAX / *_UNKNOWN) and the
/// error bitmask explicitly empty.
#[must_use]
pub fn gnss_integrity(receiver_id: u8, spoofing: SpoofingState) -> MavMessage {
    use dialect::GpsSpoofingState as S;
    MavMessage::GNSS_INTEGRITY(dialect::GNSS_INTEGRITY_DATA {
        system_errors: dialect::GpsSystemErrorFlags::empty(),
        raim_hfom: u16::MAX,
        raim_vfom: u16::MAX,
        id: receiver_id,
        authentication_state: dialect::GpsAuthenticationState::GPS_AUTHENTICATION_STATE_UNKNOWN,
        jamming_state: dialect::GpsJammingState::GPS_JAMMING_STATE_UNKNOWN,
        spoofing_state: match spoofing {
            SpoofingState::Unknown => S::GPS_SPOOFING_STATE_UNKNOWN,
            SpoofingState::NotSpoofed => S::GPS_SPOOFING_STATE_NOT_SPOOFED,
            SpoofingState::Mitigated => S::GPS_SPOOFING_STATE_MITIGATED,
            SpoofingState::Detected => S::GPS_SPOOFING_STATE_DETECTED,
        },
        raim_state: dialect::GpsRaimState::GPS_RAIM_STATE_UNKNOWN,
        corrections_quality: u8::MAX,
        system_status_summary: u8::MAX,
        gnss_signal_quality: u8::MAX,
        post_processing_quality: u8::MAX,
    })
}

/// NAMED_VALUE_FLOAT `name = value` at `time_boot_ms` (a GCS plots these).
///
/// # Errors
/// [`EncodeError::BadName`] for an empty, non-ASCII or longer-than-10-byte name;
/// [`EncodeError::NotFinite`] for a NaN/infinite value.
pub fn named_value_float(
    time_boot_ms: u32,
    name: &str,
    value: f32,
) -> Result<MavMessage, EncodeError> {
    if name.is_empty() || name.len() > NAMED_VALUE_NAME_BYTES || !name.is_ascii() {
        return Err(EncodeError::BadName {
            name: name.to_owned(),
        });
    }
    if !value.is_finite() {
        return Err(EncodeError::NotFinite { field: "value" });
    }
    Ok(MavMessage::NAMED_VALUE_FLOAT(
        dialect::NAMED_VALUE_FLOAT_DATA {
            time_boot_ms,
            value,
            name: name.into(),
        },
    ))
}

/// PARAM_VALUE and PARAM_REQUEST_READ names are at most this many bytes.
pub const PARAM_NAME_BYTES: usize = 16;

/// PARAM_REQUEST_READ of parameter `name` by name (`param_index` = −1) to `target`.
///
/// # Errors
/// [`EncodeError::BadParamName`] for an empty, non-ASCII or longer-than-16-byte name.
pub fn param_request_read(target: Target, name: &str) -> Result<MavMessage, EncodeError> {
    if name.is_empty() || name.len() > PARAM_NAME_BYTES || !name.is_ascii() {
        return Err(EncodeError::BadParamName {
            name: name.to_owned(),
        });
    }
    Ok(MavMessage::PARAM_REQUEST_READ(
        dialect::PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: target.system_id,
            target_component: target.component_id,
            param_id: name.into(),
        },
    ))
}

/// PARAM_SET of parameter `name` to the float field `wire` (the value already in the
/// autopilot's encoding: [`crate::link::vocab::ParamEncoding::encode`]) with
/// MAV_PARAM_TYPE `param_type`, to `target`.
///
/// # Errors
/// [`EncodeError::BadParamName`] as for [`param_request_read`].
pub fn param_set(
    target: Target,
    name: &str,
    wire: f32,
    param_type: u8,
) -> Result<MavMessage, EncodeError> {
    let MavMessage::PARAM_REQUEST_READ(r) = param_request_read(target, name)? else {
        return Err(EncodeError::BadParamName {
            name: name.to_owned(),
        });
    };
    Ok(MavMessage::PARAM_SET(dialect::PARAM_SET_DATA {
        param_value: wire,
        target_system: target.system_id,
        target_component: target.component_id,
        param_id: r.param_id,
        param_type: num_traits::FromPrimitive::from_u8(param_type)
            .unwrap_or(dialect::MavParamType::MAV_PARAM_TYPE_INT32),
    }))
}

/// SET_POSITION_TARGET_LOCAL_NED type mask for a velocity-only setpoint: ignore
/// position, acceleration, yaw and yaw rate (0b1101_1100_0111 = 3527, as ArduPilot's
/// guided-mode velocity control documents).
pub const VELOCITY_ONLY_TYPE_MASK: u16 = 0b1101_1100_0111;

/// SET_POSITION_TARGET_LOCAL_NED velocity setpoint (m/s, north-east-down) in
/// MAV_FRAME_LOCAL_NED.
///
/// # Errors
/// [`EncodeError::NotFinite`] / [`EncodeError::OutOfRange`] when a component is NaN
/// or beyond [`SETPOINT_SPEED_MAX_M_S`].
pub fn velocity_setpoint_ned(
    target: Target,
    time_boot_ms: u32,
    velocity_ned_m_s: [f64; 3],
) -> Result<MavMessage, EncodeError> {
    let names = ["vn", "ve", "vd"];
    let mut v = [0f32; 3];
    for ((out, value), field) in v.iter_mut().zip(velocity_ned_m_s).zip(names) {
        if !value.is_finite() {
            return Err(EncodeError::NotFinite { field });
        }
        if value.abs() > SETPOINT_SPEED_MAX_M_S {
            return Err(EncodeError::OutOfRange {
                field,
                value,
                min: -SETPOINT_SPEED_MAX_M_S,
                max: SETPOINT_SPEED_MAX_M_S,
            });
        }
        *out = value as f32;
    }
    Ok(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        dialect::SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms,
            x: 0.0,
            y: 0.0,
            z: 0.0,
            vx: v[0],
            vy: v[1],
            vz: v[2],
            afx: 0.0,
            afy: 0.0,
            afz: 0.0,
            yaw: 0.0,
            yaw_rate: 0.0,
            type_mask: dialect::PositionTargetTypemask::from_bits_retain(VELOCITY_ONLY_TYPE_MASK),
            target_system: target.system_id,
            target_component: target.component_id,
            coordinate_frame: dialect::MavFrame::MAV_FRAME_LOCAL_NED,
        },
    ))
}

/// Indices of the diagonal of a 6×6 covariance stored as its upper-right triangle,
/// row-major, in 21 floats (ODOMETRY's `pose_covariance` and `velocity_covariance`):
/// row r starts at Σ_{k<r} (6 − k), so (r, r) is at that plus 0.
pub const COVARIANCE_DIAGONAL: [usize; 6] = [0, 6, 11, 15, 18, 20];

/// The 21-float upper triangle of a 6×6 covariance whose first three states (x, y,
/// z or vx, vy, vz) have the variances σ² of `sigma` and no correlation, and whose
/// rotational states are unknown: NaN on their diagonal (elements 15, 18, 20; PX4
/// then leaves attitude alone, and ArduPilot's EKF3 skips the yaw sample of a NaN
/// angle error), every cross term 0.
#[must_use]
pub fn covariance_upper_triangle(sigma: [f64; 3]) -> [f32; 21] {
    let mut c = [0f32; 21];
    for (i, s) in sigma.iter().enumerate() {
        c[COVARIANCE_DIAGONAL[i]] = (s * s) as f32;
    }
    for &i in &COVARIANCE_DIAGONAL[3..] {
        c[i] = f32::NAN;
    }
    c
}

/// Largest |position| ODOMETRY carries, m (f32 keeps 0.01 m up to about 1e5 m).
pub const ODOMETRY_POS_MAX_M: f64 = 100_000.0;
/// Largest |velocity| ODOMETRY carries, m/s.
pub const ODOMETRY_SPEED_MAX_M_S: f64 = 100.0;
/// Largest σ ODOMETRY carries, m or m/s (a larger one says the estimate is useless).
pub const ODOMETRY_SIGMA_MAX: f64 = 10_000.0;

fn check(field: &'static str, value: f64, min: f64, max: f64) -> Result<f32, EncodeError> {
    if !value.is_finite() {
        return Err(EncodeError::NotFinite { field });
    }
    if !(min..=max).contains(&value) {
        return Err(EncodeError::OutOfRange {
            field,
            value,
            min,
            max,
        });
    }
    Ok(value as f32)
}

/// ODOMETRY carrying the companion's estimate `est` to the autopilot's ExternalNav
/// source, labelled for `frames` ([`OdometryFrames`]):
///
/// - `x, y, z`: NED metres about the origin; `vx, vy, vz`: NED m/s (ArduPilot: the
///   "body" frame of the identity quaternion, i.e. NED; PX4: MAV_FRAME_LOCAL_NED);
/// - `q`: ArduPilot the identity (we estimate no attitude: its EK3_SRC2_YAW must be a
///   compass, never 6), PX4 NaN (unknown); angular rates NaN (unknown);
/// - covariances from the σs ([`covariance_upper_triangle`]), rotations unknown;
/// - `time_usec`: the estimate's time on the monitor's clock (the vehicle's
///   GPS_RAW_INT time, µs since its boot): both autopilots jitter-correct or
///   time-sync the sender's clock;
/// - `reset_counter` as given; `estimator_type` UNKNOWN (no MAV_ESTIMATOR_TYPE names
///   a GNSS-free strapdown INS, and neither autopilot reads it); `quality` 0
///   ("unknown": the covariances carry the confidence; ArduPilot's VISO_QUAL_MIN and
///   PX4's EKF2_EV_QMIN must stay at their default 0).
///
/// # Errors
/// [`EncodeError::NotFinite`] / [`EncodeError::OutOfRange`] for a non-finite or
/// absurd position, velocity or σ (nothing is sent then: an autopilot fusing a NaN
/// is worse than one that notices the stream stopped).
pub fn odometry(est: &ExternalNavNed, frames: OdometryFrames) -> Result<MavMessage, EncodeError> {
    let names_p = ["x", "y", "z"];
    let names_v = ["vx", "vy", "vz"];
    let mut p = [0f32; 3];
    let mut v = [0f32; 3];
    for i in 0..3 {
        p[i] = check(
            names_p[i],
            est.pos_ned_m[i],
            -ODOMETRY_POS_MAX_M,
            ODOMETRY_POS_MAX_M,
        )?;
        v[i] = check(
            names_v[i],
            est.vel_ned_m_s[i],
            -ODOMETRY_SPEED_MAX_M_S,
            ODOMETRY_SPEED_MAX_M_S,
        )?;
        check("pos_sigma", est.pos_sigma_ned_m[i], 0.0, ODOMETRY_SIGMA_MAX)?;
        check(
            "vel_sigma",
            est.vel_sigma_ned_m_s[i],
            0.0,
            ODOMETRY_SIGMA_MAX,
        )?;
    }
    use dialect::MavFrame as F;
    let (frame_id, child_frame_id, q) = match frames {
        OdometryFrames::ArduPilot => (
            F::MAV_FRAME_LOCAL_FRD,
            F::MAV_FRAME_BODY_FRD,
            [1.0, 0.0, 0.0, 0.0],
        ),
        OdometryFrames::Px4 => (
            F::MAV_FRAME_LOCAL_NED,
            F::MAV_FRAME_LOCAL_NED,
            [f32::NAN, 0.0, 0.0, 0.0],
        ),
    };
    Ok(MavMessage::ODOMETRY(dialect::ODOMETRY_DATA {
        time_usec: est.time_us,
        x: p[0],
        y: p[1],
        z: p[2],
        q,
        vx: v[0],
        vy: v[1],
        vz: v[2],
        rollspeed: f32::NAN,
        pitchspeed: f32::NAN,
        yawspeed: f32::NAN,
        pose_covariance: covariance_upper_triangle(est.pos_sigma_ned_m),
        velocity_covariance: covariance_upper_triangle(est.vel_sigma_ned_m_s),
        frame_id,
        child_frame_id,
        reset_counter: est.reset_counter,
        estimator_type: dialect::MavEstimatorType::MAV_ESTIMATOR_TYPE_UNKNOWN,
        quality: 0,
    }))
}

/// MAV_CMD_EXTERNAL_POSITION_ESTIMATE wraps its transmission time at this many
/// seconds (the definition asks for a wrap of at most 250 s), so an f32 keeps µs.
pub const EXTERNAL_POSITION_WRAP_S: u64 = 250;

/// COMMAND_INT MAV_CMD_EXTERNAL_POSITION_ESTIMATE (43003) to `target`: a one-shot
/// reset of a dead-reckoning estimator to (`lat_deg`, `lon_deg`) with 1-σ
/// `accuracy_m`, in MAV_FRAME_GLOBAL (x, y = degE7; z = NaN: altitude "not used,
/// should be sent as NaN"); param1 the transmission time `time_us` wrapped at
/// [`EXTERNAL_POSITION_WRAP_S`], param2 the processing time 0 ("not known").
/// COMMAND_INT, not COMMAND_LONG: degE7 integers keep centimetres where an f32
/// degree would keep metres, and ArduPilot handles it as COMMAND_INT.
///
/// # Errors
/// [`EncodeError::NotFinite`] / [`EncodeError::OutOfRange`] for a latitude beyond
/// ±90°, a longitude beyond ±180°, or a negative or non-finite accuracy.
pub fn external_position_estimate(
    target: Target,
    time_us: u64,
    lat_deg: f64,
    lon_deg: f64,
    accuracy_m: f64,
) -> Result<MavMessage, EncodeError> {
    check("lat", lat_deg, -90.0, 90.0)?;
    check("lon", lon_deg, -180.0, 180.0)?;
    let accuracy = check("accuracy", accuracy_m, 0.0, ODOMETRY_SIGMA_MAX)?;
    let wrapped_us = time_us % (EXTERNAL_POSITION_WRAP_S * 1_000_000);
    Ok(MavMessage::COMMAND_INT(dialect::COMMAND_INT_DATA {
        param1: (wrapped_us as f64 * 1e-6) as f32,
        param2: 0.0,
        param3: accuracy,
        param4: f32::NAN,
        x: (lat_deg * 1e7).round() as i32,
        y: (lon_deg * 1e7).round() as i32,
        z: f32::NAN,
        command: dialect::MavCmd::MAV_CMD_EXTERNAL_POSITION_ESTIMATE,
        target_system: target.system_id,
        target_component: target.component_id,
        frame: dialect::MavFrame::MAV_FRAME_GLOBAL,
        current: 0,
        autocontinue: 0,
    }))
}

/// The raw bytes of one frame (`header` + `msg`, unsigned) in `version`, as the crate
/// serialises it: what tlogs store and what goes on the wire.
///
/// # Errors
/// [`EncodeError::Mavlink2Only`] when a MAVLink 1 frame is asked for a message id
/// above 255.
pub fn frame_bytes(
    header: MavHeader,
    version: MavlinkVersion,
    msg: &MavMessage,
) -> Result<Vec<u8>, EncodeError> {
    use mavlink::Message;
    let mut out = Vec::with_capacity(64);
    mavlink::write_versioned_msg(&mut out, version, header, msg).map_err(|_| {
        EncodeError::Mavlink2Only {
            name: msg.message_name(),
        }
    })?;
    Ok(out)
}

impl Identity {
    /// The header for a frame with `sequence` (connections overwrite the sequence).
    #[must_use]
    pub fn header(&self, sequence: u8) -> MavHeader {
        MavHeader {
            system_id: u32::from(self.system_id),
            component_id: self.component_id,
            sequence,
        }
    }
}

impl Command {
    pub(crate) fn mav_cmd(&self) -> dialect::MavCmd {
        match self {
            Self::SetMessageInterval { .. } => dialect::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            Self::RequestMessage { .. } => dialect::MavCmd::MAV_CMD_REQUEST_MESSAGE,
            Self::SetMode(_) | Self::SetPx4Mode(_) => dialect::MavCmd::MAV_CMD_DO_SET_MODE,
            Self::SetEkfSourceSet { .. } => dialect::MavCmd::MAV_CMD_SET_EKF_SOURCE_SET,
        }
    }

    /// param1..param7 of the COMMAND_LONG.
    fn params(&self) -> [f32; 7] {
        // Message ids and intervals are integers carried in floats, as the MAVLink
        // command definitions specify; ids < 2^24 are exact in f32.
        match *self {
            Self::SetMessageInterval {
                message_id,
                interval_us,
            } => [
                message_id as f32,
                interval_us as f32,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
            Self::RequestMessage { message_id } => {
                [message_id as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            }
            // param1: MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2: custom mode.
            Self::SetMode(mode) => [1.0, mode.custom_mode() as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
            // PX4: param2 main mode, param3 sub mode (`vocab::px4`).
            Self::SetPx4Mode(mode) => [
                1.0,
                f32::from(mode.main),
                f32::from(mode.sub),
                0.0,
                0.0,
                0.0,
                0.0,
            ],
            Self::SetEkfSourceSet { set } => [f32::from(set), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::telemetry::{Decoded, TelemetryDecoder};
    use crate::link::vocab::{CopterMode, MAV_CMD_DO_SET_MODE, Stream, TargetSystem};
    use mavlink::{Message, MessageData};

    #[test]
    fn param_request_read_is_by_name_and_its_answer_decodes() {
        let m = param_request_read(Target::autopilot(3), "EK3_SRC2_POSXY").unwrap();
        let MavMessage::PARAM_REQUEST_READ(r) = &m else {
            panic!("{m:?}")
        };
        assert_eq!(r.param_index, -1);
        assert_eq!((r.target_system, r.target_component), (3, 1));
        assert_eq!(r.param_id.to_str().unwrap(), "EK3_SRC2_POSXY");
        for bad in ["", "A_NAME_LONGER_THAN_16", "ÉK3"] {
            assert!(
                matches!(
                    param_request_read(Target::autopilot(1), bad),
                    Err(EncodeError::BadParamName { .. })
                ),
                "{bad}"
            );
        }
        // The answer, as ArduPilot sends it (NUL-padded name, index -1).
        let mut id = [0u8; 16];
        id[..9].copy_from_slice(b"VISO_TYPE");
        let answer = |value: f32| {
            MavMessage::PARAM_VALUE(dialect::PARAM_VALUE_DATA {
                param_value: value,
                param_count: 32,
                param_index: u16::MAX,
                param_id: id.into(),
                param_type: dialect::MavParamType::MAV_PARAM_TYPE_INT8,
            })
        };
        let mut d = TelemetryDecoder::new(TargetSystem::Fixed(3));
        let header = MavHeader {
            system_id: 3,
            component_id: 1,
            sequence: 0,
        };
        assert_eq!(
            d.decode(&header, &answer(1.0)),
            Ok(Decoded::Telemetry(
                crate::link::vocab::Telemetry::ParamValue(crate::link::vocab::ParamValue {
                    component_id: 1,
                    name: "VISO_TYPE".to_owned(),
                    value: 1.0,
                    param_type: 2,
                })
            ))
        );
        // An integer's float field may hold any bits (PX4's bytewise encoding); a
        // float parameter must be finite.
        assert!(d.decode(&header, &answer(f32::NAN)).is_ok());
        let mut real = answer(f32::NAN);
        if let MavMessage::PARAM_VALUE(p) = &mut real {
            p.param_type = dialect::MavParamType::MAV_PARAM_TYPE_REAL32;
        }
        assert!(d.decode(&header, &real).is_err());
        let stranger = MavHeader {
            system_id: 4,
            ..header
        };
        assert!(matches!(
            d.decode(&stranger, &answer(1.0)),
            Ok(Decoded::OtherSystem { .. })
        ));
    }

    #[test]
    fn stream_ids_are_the_dialects() {
        let pairs = [
            (Stream::GpsRawInt, dialect::GPS_RAW_INT_DATA::ID),
            (
                Stream::GlobalPositionInt,
                dialect::GLOBAL_POSITION_INT_DATA::ID,
            ),
            (Stream::SysStatus, dialect::SYS_STATUS_DATA::ID),
            (Stream::SimState, dialect::SIM_STATE_DATA::ID),
            (Stream::EkfStatusReport, dialect::EKF_STATUS_REPORT_DATA::ID),
            (Stream::HomePosition, dialect::HOME_POSITION_DATA::ID),
            (Stream::AdsbVehicle, dialect::ADSB_VEHICLE_DATA::ID),
            (Stream::HighresImu, dialect::HIGHRES_IMU_DATA::ID),
            (Stream::ScaledImu, dialect::SCALED_IMU_DATA::ID),
            (Stream::RawImu, dialect::RAW_IMU_DATA::ID),
            (Stream::Attitude, dialect::ATTITUDE_DATA::ID),
            (Stream::ScaledPressure, dialect::SCALED_PRESSURE_DATA::ID),
        ];
        for (s, id) in pairs {
            assert_eq!(s.message_id(), id, "{s:?}");
        }
        let cmds = [
            (
                Command::SetMode(CopterMode::Rtl),
                dialect::MavCmd::MAV_CMD_DO_SET_MODE,
            ),
            (
                Command::SetEkfSourceSet { set: 2 },
                dialect::MavCmd::MAV_CMD_SET_EKF_SOURCE_SET,
            ),
            (
                Stream::GpsRawInt.at_interval(200_000),
                dialect::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            ),
            (
                Stream::HomePosition.request_once(),
                dialect::MavCmd::MAV_CMD_REQUEST_MESSAGE,
            ),
        ];
        for (c, mav) in cmds {
            assert_eq!(c.command_id(), mav as u32, "{c:?}");
            assert_eq!(c.mav_cmd(), mav);
        }
    }

    #[test]
    fn heartbeat_is_not_armed_and_not_an_autopilot() {
        let MavMessage::HEARTBEAT(hb) = heartbeat() else {
            panic!("not a heartbeat");
        };
        assert_eq!(
            hb.base_mode.bits(),
            0,
            "a default base_mode would claim ARMED"
        );
        assert_eq!(hb.mavtype as u8, 18);
        assert_eq!(hb.autopilot as u8, 8);
        // And the generated default really is the trap the module doc describes.
        assert_eq!(dialect::HEARTBEAT_DATA::default().base_mode.bits(), 128);
    }

    #[test]
    fn identity_is_never_the_gcs_default() {
        let h = Identity::companion(7).header(0);
        assert_eq!((h.system_id, h.component_id), (7, 191));
        assert_ne!(h, MavHeader::default());
    }

    #[test]
    fn command_long_params_follow_the_definitions() {
        let t = Target::autopilot(1);
        let MavMessage::COMMAND_LONG(c) = command_long(t, &Command::SetMode(CopterMode::Rtl), 2)
        else {
            panic!("not a command");
        };
        assert_eq!(c.command as u32, MAV_CMD_DO_SET_MODE);
        assert_eq!((c.param1, c.param2), (1.0, 6.0));
        assert_eq!(c.confirmation, 2);
        assert_eq!((c.target_system, c.target_component), (1, 1));

        let MavMessage::COMMAND_LONG(c) = command_long(t, &Command::SetEkfSourceSet { set: 2 }, 0)
        else {
            panic!("not a command");
        };
        assert_eq!(c.command as u32, 42007);
        assert_eq!(c.param1, 2.0);

        let MavMessage::COMMAND_LONG(c) = command_long(
            t,
            &Command::SetMessageInterval {
                message_id: 24,
                interval_us: 200_000,
            },
            0,
        ) else {
            panic!("not a command");
        };
        assert_eq!(c.command as u32, 511);
        assert_eq!((c.param1, c.param2), (24.0, 200_000.0));
    }

    #[test]
    fn streams_have_their_mavlink_ids() {
        let ids: Vec<u32> = [
            Stream::GpsRawInt,
            Stream::GlobalPositionInt,
            Stream::SysStatus,
            Stream::SimState,
            Stream::EkfStatusReport,
            Stream::HomePosition,
            Stream::AdsbVehicle,
        ]
        .into_iter()
        .map(Stream::message_id)
        .collect();
        assert_eq!(ids, [24, 33, 1, 108, 193, 242, 246]);
        assert_eq!(
            Stream::GpsRawInt.at_interval(200_000),
            Command::SetMessageInterval {
                message_id: 24,
                interval_us: 200_000
            }
        );
        let MavMessage::HEARTBEAT(hb) = heartbeat_with_status(SystemStatus::Critical) else {
            panic!()
        };
        assert_eq!((hb.system_status as u8, hb.base_mode.bits()), (5, 0));
    }

    #[test]
    fn copter_mode_numbers_and_names_round_trip() {
        assert_eq!(CopterMode::Guided.custom_mode(), 4);
        assert_eq!(CopterMode::Brake.custom_mode(), 17);
        for m in CopterMode::ALL {
            assert_eq!(CopterMode::from_custom_mode(m.custom_mode()), Some(m));
            assert_eq!(CopterMode::from_name(&m.name().to_lowercase()), Some(m));
        }
        assert_eq!(CopterMode::from_name("nope"), None);
    }

    #[test]
    fn statustext_chunks_long_text_at_char_boundaries() {
        let short = statustext(Severity::Warning, "GNSS spoofing suspected", 9).unwrap();
        assert_eq!(short.len(), 1);
        let MavMessage::STATUSTEXT(s) = &short[0] else {
            panic!()
        };
        assert_eq!(s.id, 0);
        assert_eq!(s.text.to_str().unwrap(), "GNSS spoofing suspected");

        let long = "é".repeat(40); // 80 bytes, 2-byte chars
        let parts = statustext(Severity::Info, &long, 3).unwrap();
        assert_eq!(parts.len(), 2);
        let mut joined = String::new();
        for (i, p) in parts.iter().enumerate() {
            let MavMessage::STATUSTEXT(s) = p else {
                panic!()
            };
            assert_eq!((s.id, usize::from(s.chunk_seq)), (3, i));
            joined.push_str(s.text.to_str().unwrap());
        }
        assert_eq!(joined, long);
        assert!(statustext(Severity::Info, &"x".repeat(201), 1).is_err());
    }

    #[test]
    fn named_value_and_setpoint_validate() {
        assert!(named_value_float(0, "q", 1.0).is_ok());
        assert!(matches!(
            named_value_float(0, "much_too_long", 1.0),
            Err(EncodeError::BadName { .. })
        ));
        assert!(named_value_float(0, "q", f32::NAN).is_err());
        let t = Target::autopilot(1);
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) =
            velocity_setpoint_ned(t, 5, [1.0, -2.0, 0.5]).unwrap()
        else {
            panic!()
        };
        assert_eq!((s.vx, s.vy, s.vz), (1.0, -2.0, 0.5));
        assert_eq!(s.type_mask.bits(), 3527);
        assert!(velocity_setpoint_ned(t, 5, [f64::NAN, 0.0, 0.0]).is_err());
        assert!(velocity_setpoint_ned(t, 5, [0.0, 99.0, 0.0]).is_err());
    }

    fn estimate() -> ExternalNavNed {
        ExternalNavNed::from_enu_about_home(
            7_000_000,
            [100.0, -250.0, 30.0],
            [1.5, 2.5, -0.5],
            [3.0, 4.0, 6.0],
            [0.3, 0.4, 0.6],
            [10.0, -20.0, 1.0],
            2,
        )
    }

    #[test]
    fn enu_about_home_becomes_ned_about_the_origin_and_back() {
        let e = estimate();
        // north = ENU y + home north; east = ENU x + home east; down = −up + home down.
        assert_eq!(e.pos_ned_m, [-250.0 + 10.0, 100.0 - 20.0, -30.0 + 1.0]);
        assert_eq!(e.vel_ned_m_s, [2.5, 1.5, 0.5]);
        assert_eq!(e.pos_sigma_ned_m, [4.0, 3.0, 6.0]);
        assert_eq!(e.vel_sigma_ned_m_s, [0.4, 0.3, 0.6]);
        assert_eq!(
            e.pos_enu_about_home([10.0, -20.0, 1.0]),
            [100.0, -250.0, 30.0]
        );
        assert_eq!(
            crate::link::vocab::ned_to_enu(e.vel_ned_m_s),
            [1.5, 2.5, -0.5]
        );
        assert_eq!(e.horizontal_sigma_m(), 4.0);
    }

    #[test]
    fn covariance_is_the_upper_triangle_row_major() {
        // Enumerate (r, c), c ≥ r, row-major: the diagonal falls where the constant says.
        let mut k = 0;
        for (r, &diagonal) in COVARIANCE_DIAGONAL.iter().enumerate() {
            for c in r..6 {
                if r == c {
                    assert_eq!(diagonal, k, "({r}, {r})");
                }
                k += 1;
            }
        }
        assert_eq!(k, 21);
        let c = covariance_upper_triangle([1.0, 2.0, 3.0]);
        assert_eq!((c[0], c[6], c[11]), (1.0, 4.0, 9.0));
        assert!(c[15].is_nan() && c[18].is_nan() && c[20].is_nan());
        let off: Vec<usize> = (0..21)
            .filter(|i| !COVARIANCE_DIAGONAL.contains(i))
            .collect();
        assert!(off.iter().all(|&i| c[i] == 0.0), "{c:?}");
    }

    #[test]
    fn odometry_round_trips_through_the_wire_in_both_conventions() {
        let e = estimate();
        for frames in [OdometryFrames::ArduPilot, OdometryFrames::Px4] {
            let msg = odometry(&e, frames).unwrap();
            let bytes =
                frame_bytes(Identity::companion(1).header(0), MavlinkVersion::V2, &msg).unwrap();
            let (_, back) = mavlink::MavlinkReader::new(&bytes[..])
                .read_any_message::<MavMessage>()
                .unwrap();
            let MavMessage::ODOMETRY(o) = back else {
                panic!("not ODOMETRY")
            };
            assert_eq!(o.time_usec, 7_000_000);
            assert_eq!((o.x, o.y, o.z), (-240.0, 80.0, -29.0));
            assert_eq!((o.vx, o.vy, o.vz), (2.5, 1.5, 0.5));
            assert_eq!((o.pose_covariance[0], o.pose_covariance[6]), (16.0, 9.0));
            assert_eq!(o.pose_covariance[11], 36.0);
            assert!((o.velocity_covariance[0] - 0.16).abs() < 1e-6);
            assert!(o.pose_covariance[15].is_nan() && o.velocity_covariance[20].is_nan());
            assert!(o.rollspeed.is_nan() && o.yawspeed.is_nan());
            assert_eq!((o.reset_counter, o.quality), (2, 0));
            // Back to ENU about home.
            let back_enu = ExternalNavNed {
                pos_ned_m: [f64::from(o.x), f64::from(o.y), f64::from(o.z)],
                ..e
            }
            .pos_enu_about_home([10.0, -20.0, 1.0]);
            assert_eq!(back_enu, [100.0, -250.0, 30.0]);
            match frames {
                OdometryFrames::ArduPilot => {
                    // GCS_MAVLINK::handle_odometry drops anything else.
                    assert_eq!((o.frame_id as u8, o.child_frame_id as u8), (20, 12));
                    assert_eq!(o.q, [1.0, 0.0, 0.0, 0.0]);
                }
                OdometryFrames::Px4 => {
                    assert_eq!((o.frame_id as u8, o.child_frame_id as u8), (1, 1));
                    assert!(o.q[0].is_nan());
                }
            }
        }
        assert_eq!(OdometryFrames::for_autopilot(3), OdometryFrames::ArduPilot);
        assert_eq!(OdometryFrames::for_autopilot(12), OdometryFrames::Px4);
    }

    #[test]
    fn odometry_refuses_nan_and_absurd_values() {
        let mut e = estimate();
        e.pos_ned_m[1] = f64::NAN;
        assert_eq!(
            odometry(&e, OdometryFrames::ArduPilot),
            Err(EncodeError::NotFinite { field: "y" })
        );
        let mut e = estimate();
        e.vel_ned_m_s[2] = 1e3;
        assert!(matches!(
            odometry(&e, OdometryFrames::ArduPilot),
            Err(EncodeError::OutOfRange { field: "vz", .. })
        ));
        let mut e = estimate();
        e.pos_sigma_ned_m[0] = -1.0;
        assert!(odometry(&e, OdometryFrames::Px4).is_err());
    }

    #[test]
    fn external_position_estimate_is_a_global_command_int() {
        let t = Target::autopilot(1);
        let MavMessage::COMMAND_INT(c) =
            external_position_estimate(t, 251_500_000, 47.397_742_1, 8.545_594_3, 4.0).unwrap()
        else {
            panic!("not COMMAND_INT")
        };
        assert_eq!(c.command as u32, 43003);
        assert_eq!(c.frame as u8, 0, "MAV_FRAME_GLOBAL");
        assert_eq!((c.x, c.y), (473_977_421, 85_455_943));
        assert!(c.z.is_nan());
        assert!(
            (c.param1 - 1.5).abs() < 1e-6,
            "wrapped at 250 s: {}",
            c.param1
        );
        assert_eq!((c.param2, c.param3), (0.0, 4.0));
        assert_eq!((c.target_system, c.target_component), (1, 1));
        assert!(external_position_estimate(t, 0, 91.0, 0.0, 1.0).is_err());
        assert!(external_position_estimate(t, 0, 0.0, 0.0, f64::NAN).is_err());
    }

    #[test]
    fn lat_lon_offsets_follow_the_wgs84_radii() {
        // 1° of latitude is 111.2 km near 47° N; 1° of longitude 75.9 km there.
        let (lat, lon) = crate::link::vocab::offset_lat_lon_deg(47.0, 8.0, 1_000.0, 1_000.0);
        assert!(((lat - 47.0) * 111_180.0 - 1_000.0).abs() < 2.0, "{lat}");
        assert!(((lon - 8.0) * 75_960.0 - 1_000.0).abs() < 3.0, "{lon}");
        assert_eq!(
            crate::link::vocab::offset_lat_lon_deg(47.0, 8.0, 0.0, 0.0),
            (47.0, 8.0)
        );
    }

    #[test]
    fn gnss_integrity_round_trips_through_the_wire() {
        let msg = gnss_integrity(0, SpoofingState::Detected);
        let bytes =
            frame_bytes(Identity::companion(1).header(5), MavlinkVersion::V2, &msg).unwrap();
        let mut r = mavlink::MavlinkReader::new(&bytes[..]);
        let (h, back) = r.read_any_message::<MavMessage>().unwrap();
        assert_eq!((h.system_id, h.component_id, h.sequence), (1, 191, 5));
        assert_eq!(back.message_name(), "GNSS_INTEGRITY");
        let MavMessage::GNSS_INTEGRITY(g) = back else {
            panic!()
        };
        assert_eq!(g.spoofing_state as u8, 3);
        assert_eq!(g.system_errors.bits(), 0);
        // MAVLink 1 cannot carry GNSS_INTEGRITY (id 441).
        assert!(frame_bytes(Identity::companion(1).header(0), MavlinkVersion::V1, &msg).is_err());
        // Our own heartbeat decodes as a non-autopilot and does not lock a decoder.
        let hb = frame_bytes(
            Identity::companion(1).header(0),
            MavlinkVersion::V2,
            &heartbeat(),
        )
        .unwrap();
        let (h, m) = mavlink::MavlinkReader::new(&hb[..])
            .read_any_message::<MavMessage>()
            .unwrap();
        let mut d = TelemetryDecoder::new(TargetSystem::FirstAutopilot);
        assert!(matches!(d.decode(&h, &m), Ok(Decoded::OtherSystem { .. })));
        // Even with the vehicle's system id, our own frames are not telemetry.
        let mut d = TelemetryDecoder::new(TargetSystem::Fixed(1));
        assert_eq!(d.decode(&h, &m), Ok(Decoded::Ignored));
    }
}
