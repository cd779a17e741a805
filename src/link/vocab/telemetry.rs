//! What the autopilot sends, as the tick reads it: validated telemetry records in SI
//! units (HEARTBEAT, GPS_RAW_INT, GLOBAL_POSITION_INT, ADSB_VEHICLE, HOME_POSITION,
//! GPS_GLOBAL_ORIGIN, COMMAND_ACK, SIM_STATE, EKF_STATUS_REPORT, the inertial samples,
//! commands and TIMESYNC requests to the companion), and a record with its time.

use super::*;
use crate::time::VehicleUs;

/// MAV_AUTOPILOT_INVALID: the sender is not a flight controller.
const MAV_AUTOPILOT_INVALID: u8 = 8;
/// MAV_TYPE_GCS: a ground station.
const MAV_TYPE_GCS: u8 = 6;
/// MAV_AUTOPILOT_ARDUPILOTMEGA: ArduPilot.
const MAV_AUTOPILOT_ARDUPILOTMEGA: u8 = 3;

/// MAV_STATE of a heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SystemStatus {
    /// MAV_STATE_UNINIT.
    Uninit,
    /// MAV_STATE_BOOT.
    Boot,
    /// MAV_STATE_CALIBRATING.
    Calibrating,
    /// MAV_STATE_STANDBY: ready, on the ground.
    Standby,
    /// MAV_STATE_ACTIVE: flying.
    Active,
    /// MAV_STATE_CRITICAL.
    Critical,
    /// MAV_STATE_EMERGENCY.
    Emergency,
    /// MAV_STATE_POWEROFF.
    Poweroff,
    /// MAV_STATE_FLIGHT_TERMINATION.
    FlightTermination,
}

/// HEARTBEAT: liveness, vehicle type, mode and armed state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heartbeat {
    /// Sender system id.
    pub system_id: u8,
    /// Sender component id.
    pub component_id: u8,
    /// MAV_TYPE code (2 = quadrotor, 6 = GCS, 18 = onboard controller, …).
    pub mav_type: u8,
    /// MAV_AUTOPILOT code (3 = ArduPilot, 12 = PX4, 8 = invalid / not an autopilot).
    pub autopilot: u8,
    /// MAV_MODE_FLAG bits.
    pub base_mode: u8,
    /// Autopilot-specific mode (ArduCopter mode number when custom mode is enabled).
    pub custom_mode: u32,
    /// MAV_MODE_FLAG_SAFETY_ARMED is set.
    pub armed: bool,
    /// MAV_STATE.
    pub system_status: SystemStatus,
    /// MAVLink version field of the heartbeat (3 for MAVLink 2 stacks).
    pub mavlink_version: u8,
}

impl Heartbeat {
    /// The sender is a flight controller (not a GCS, companion, camera, …).
    #[must_use]
    pub fn is_autopilot(&self) -> bool {
        self.autopilot != MAV_AUTOPILOT_INVALID && self.mav_type != MAV_TYPE_GCS
    }

    /// The ArduCopter mode, when this is an ArduPilot heartbeat with
    /// MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and a mode number known to [`CopterMode`].
    #[must_use]
    pub fn copter_mode(&self) -> Option<CopterMode> {
        let custom_mode_enabled = self.base_mode & 1 != 0;
        (self.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA && custom_mode_enabled)
            .then(|| CopterMode::from_custom_mode(self.custom_mode))
            .flatten()
    }
}

/// GPS_RAW_INT fix type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum FixType {
    /// No GPS connected.
    NoGps,
    /// No position information.
    NoFix,
    /// 2D position.
    Fix2d,
    /// 3D position.
    Fix3d,
    /// DGPS/SBAS aided 3D position.
    Dgps,
    /// RTK float.
    RtkFloat,
    /// RTK fixed.
    RtkFixed,
    /// Static fixed (base stations).
    Static,
    /// PPP 3D position.
    Ppp,
}

impl FixType {
    /// At least a 3D fix (a position the tick can use).
    #[must_use]
    pub fn is_3d(self) -> bool {
        self >= Self::Fix3d
    }

    /// Short name for reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::NoGps => "no_gps",
            Self::NoFix => "no_fix",
            Self::Fix2d => "2d",
            Self::Fix3d => "3d",
            Self::Dgps => "dgps",
            Self::RtkFloat => "rtk_float",
            Self::RtkFixed => "rtk_fixed",
            Self::Static => "static",
            Self::Ppp => "ppp",
        }
    }
}

/// GPS_RAW_INT: the GNSS receiver's fix (spoofed or not), including the MAVLink 2
/// extension fields.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsRaw {
    /// Receiver timestamp (µs, since boot or the UNIX epoch; 0 = unknown), the
    /// vehicle's clock.
    pub time_us: VehicleUs,
    /// Latitude (deg, WGS84).
    pub lat_deg: f64,
    /// Longitude (deg, WGS84).
    pub lon_deg: f64,
    /// Altitude above mean sea level (m).
    pub alt_msl_m: f64,
    /// Altitude above the WGS84 ellipsoid (m); `None` when not sent (MAVLink 1 or 0).
    pub alt_ellipsoid_m: Option<f64>,
    /// Horizontal dilution of precision (eph / 100); `None` if unknown.
    pub hdop: Option<f64>,
    /// Vertical dilution of precision (epv / 100); `None` if unknown.
    pub vdop: Option<f64>,
    /// Ground speed (m/s); `None` if unknown.
    pub ground_speed_m_s: Option<f64>,
    /// Course over ground (deg, [0, 360)); `None` if unknown.
    pub course_deg: Option<f64>,
    /// Fix type.
    pub fix_type: FixType,
    /// Satellites visible; `None` if unknown.
    pub satellites_visible: Option<u8>,
    /// Horizontal position uncertainty (m); `None` if not sent.
    pub h_acc_m: Option<f64>,
    /// Vertical position uncertainty (m); `None` if not sent.
    pub v_acc_m: Option<f64>,
    /// Speed uncertainty (m/s); `None` if not sent.
    pub vel_acc_m_s: Option<f64>,
    /// Heading uncertainty (deg); `None` if not sent.
    pub hdg_acc_deg: Option<f64>,
}

impl GpsRaw {
    /// A fix with only time, position, fix type and satellites (every optional
    /// field `None`): what an in-process world or a test knows.
    #[must_use]
    pub fn position(
        time_us: VehicleUs,
        lat_deg: f64,
        lon_deg: f64,
        alt_msl_m: f64,
        fix_type: FixType,
        satellites_visible: Option<u8>,
    ) -> Self {
        Self {
            time_us,
            lat_deg,
            lon_deg,
            alt_msl_m,
            alt_ellipsoid_m: None,
            hdop: None,
            vdop: None,
            ground_speed_m_s: None,
            course_deg: None,
            fix_type,
            satellites_visible,
            h_acc_m: None,
            v_acc_m: None,
            vel_acc_m_s: None,
            hdg_acc_deg: None,
        }
    }
}

/// GLOBAL_POSITION_INT: the autopilot's fused estimate (GNSS or inertial source).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalPosition {
    /// Time since autopilot boot (ms).
    pub time_boot_ms: u32,
    /// Latitude (deg).
    pub lat_deg: f64,
    /// Longitude (deg).
    pub lon_deg: f64,
    /// Altitude above mean sea level (m).
    pub alt_msl_m: f64,
    /// Altitude above home (m).
    pub relative_alt_m: f64,
    /// Velocity north (m/s).
    pub vn_m_s: f64,
    /// Velocity east (m/s).
    pub ve_m_s: f64,
    /// Velocity down (m/s).
    pub vd_m_s: f64,
    /// Heading (deg, [0, 360)); `None` if unknown.
    pub heading_deg: Option<f64>,
}

/// ADSB_VEHICLE: one traffic report (the obstacle of the state Φ, eq 9).
#[derive(Debug, Clone, PartialEq)]
pub struct AdsbVehicle {
    /// ICAO 24-bit address.
    pub icao_address: u32,
    /// Latitude (deg).
    pub lat_deg: f64,
    /// Longitude (deg).
    pub lon_deg: f64,
    /// Altitude (m, ASL, barometric or geometric per `altitude_geometric`).
    pub altitude_m: f64,
    /// The altitude is GNSS (geometric) rather than pressure (QNH).
    pub altitude_geometric: bool,
    /// Course over ground (deg, [0, 360)).
    pub heading_deg: f64,
    /// Horizontal speed (m/s).
    pub hor_velocity_m_s: f64,
    /// Vertical speed, positive up (m/s).
    pub ver_velocity_m_s: f64,
    /// ADSB_FLAGS bits (validity of each field).
    pub flags: u16,
    /// Callsign (trimmed; empty if none).
    pub callsign: String,
    /// Squawk code.
    pub squawk: u16,
    /// Age of the report (s).
    pub tslc_s: u8,
}

impl AdsbVehicle {
    /// ADSB_FLAGS_VALID_COORDS.
    #[must_use]
    pub fn coords_valid(&self) -> bool {
        self.flags & 1 != 0
    }
    /// ADSB_FLAGS_VALID_ALTITUDE.
    #[must_use]
    pub fn altitude_valid(&self) -> bool {
        self.flags & 2 != 0
    }
    /// ADSB_FLAGS_VALID_HEADING.
    #[must_use]
    pub fn heading_valid(&self) -> bool {
        self.flags & 4 != 0
    }
    /// ADSB_FLAGS_VALID_VELOCITY.
    #[must_use]
    pub fn velocity_valid(&self) -> bool {
        self.flags & 8 != 0
    }
}

/// HOME_POSITION: the local origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomePosition {
    /// Latitude (deg).
    pub lat_deg: f64,
    /// Longitude (deg).
    pub lon_deg: f64,
    /// Altitude above mean sea level (m).
    pub alt_msl_m: f64,
    /// Home in the autopilot's local NED frame (m): north, east, down.
    pub local_ned_m: [f64; 3],
    /// Timestamp, the vehicle's clock; 0 if not sent.
    pub time_us: VehicleUs,
}

/// GPS_GLOBAL_ORIGIN: where the autopilot's local NED frame (ArduPilot: the EKF
/// origin) is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalOrigin {
    /// Latitude (deg).
    pub lat_deg: f64,
    /// Longitude (deg).
    pub lon_deg: f64,
    /// Altitude above mean sea level (m).
    pub alt_msl_m: f64,
}

/// GPS_GLOBAL_ORIGIN's message id (REQUEST_MESSAGE param1).
pub const GPS_GLOBAL_ORIGIN_ID: u32 = 49;

/// MAV_RESULT of a COMMAND_ACK.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum CommandResult {
    /// Executed.
    Accepted,
    /// Valid but not executable now; retrying later may work.
    TemporarilyRejected,
    /// Invalid (bad parameters) and will not be executed.
    Denied,
    /// Not supported by the receiver.
    Unsupported,
    /// Executed but failed.
    Failed,
    /// Being executed; a final ack follows.
    InProgress,
    /// Cancelled.
    Cancelled,
    /// Only accepted as COMMAND_LONG.
    CommandLongOnly,
    /// Only accepted as COMMAND_INT.
    CommandIntOnly,
    /// The frame is not supported.
    UnsupportedFrame,
    /// The sender is not in control of the vehicle.
    NotInControl,
}

impl CommandResult {
    /// Short name for reports and logs.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Accepted => "accepted",
            Self::TemporarilyRejected => "temporarily_rejected",
            Self::Denied => "denied",
            Self::Unsupported => "unsupported",
            Self::Failed => "failed",
            Self::InProgress => "in_progress",
            Self::Cancelled => "cancelled",
            Self::CommandLongOnly => "command_long_only",
            Self::CommandIntOnly => "command_int_only",
            Self::UnsupportedFrame => "unsupported_frame",
            Self::NotInControl => "not_in_control",
        }
    }
}

/// COMMAND_ACK: the answer to a COMMAND_LONG.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandAck {
    /// Sender system id.
    pub system_id: u8,
    /// Sender component id.
    pub component_id: u8,
    /// MAV_CMD id of the acknowledged command.
    pub command_id: u32,
    /// Result.
    pub result: CommandResult,
    /// Progress (%) when in progress; 255 if unknown.
    pub progress: u8,
    /// Command-specific extra result.
    pub result_param2: i32,
    /// Addressee system id (0 when not sent: MAVLink 1).
    pub target_system: u8,
    /// Addressee component id (0 when not sent).
    pub target_component: u8,
}

/// A command addressed to the companion (target = the vehicle's system id,
/// component [`COMPANION_COMPONENT_ID`]), as COMMAND_LONG or COMMAND_INT. The
/// daemon answers it with a COMMAND_ACK to the sender.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompanionCommand {
    /// Sender system id (a GCS: 255; the autopilot routes it to us).
    pub system_id: u8,
    /// Sender component id.
    pub component_id: u8,
    /// MAV_CMD id.
    pub command_id: u32,
    /// param1 (as sent; may be NaN).
    pub param1: f32,
    /// Sent as COMMAND_INT (else COMMAND_LONG).
    pub command_int: bool,
}

impl CompanionCommand {
    /// MAV_CMD_SET_EKF_SOURCE_SET with param1 = 1: "back to source set 1 (GNSS)",
    /// the operator's command that re-admits GNSS into the companion's filter after
    /// the `extnav` rollback.
    #[must_use]
    pub fn is_resume_gnss(&self) -> bool {
        // Only 1 itself (pymavlink sends 1.0): 0.6 or 1.4 are not "set 1"; NaN is not.
        self.command_id == MAV_CMD_SET_EKF_SOURCE_SET && (self.param1 - 1.0).abs() < 1e-6
    }

    /// Where the answer goes: the sender.
    #[must_use]
    pub fn sender(&self) -> Target {
        Target {
            system_id: self.system_id,
            component_id: self.component_id,
        }
    }
}

/// A TIMESYNC request from the vehicle (`tc1` = 0), broadcast or addressed to the
/// companion: the sender aligns its clock with ours from the answer (PX4's EKF2
/// external-vision timestamps). Answered with `tc1` = our time and `ts1` echoed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimesyncRequest {
    /// Sender system id (the vehicle's).
    pub system_id: u8,
    /// Sender component id.
    pub component_id: u8,
    /// The sender's timestamp `ts1` (ns, its boot or UNIX time), mirrored back.
    pub ts1_ns: i64,
}

impl TimesyncRequest {
    /// Where the answer goes: the sender.
    #[must_use]
    pub fn sender(&self) -> Target {
        Target {
            system_id: self.system_id,
            component_id: self.component_id,
        }
    }
}

/// PARAM_VALUE: one autopilot parameter, as the autopilot answered a
/// PARAM_REQUEST_READ, PARAM_REQUEST_LIST or PARAM_SET (the value is the float on
/// the wire: ArduPilot casts its integer parameters to float).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamValue {
    /// Sender component id (the autopilot's, 1).
    pub component_id: u8,
    /// The parameter's name (at most 16 characters, NUL padding removed).
    pub name: String,
    /// Its float field as received: the value itself for a float parameter (finite),
    /// the integer cast (ArduPilot) or its bytes (PX4) for an integer one
    /// ([`super::ParamEncoding`] reads it).
    pub value: f32,
    /// MAV_PARAM_TYPE of the value (6 = INT32, 9 = REAL32, …).
    pub param_type: u8,
}

/// SIM_STATE: ground truth from a simulator (scores true deviation in rehearsals).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimState {
    /// True latitude (deg).
    pub lat_deg: f64,
    /// True longitude (deg).
    pub lon_deg: f64,
    /// True altitude (m).
    pub alt_m: f64,
    /// True velocity north (m/s).
    pub vn_m_s: f64,
    /// True velocity east (m/s).
    pub ve_m_s: f64,
    /// True velocity down (m/s).
    pub vd_m_s: f64,
    /// Roll (rad).
    pub roll_rad: f64,
    /// Pitch (rad).
    pub pitch_rad: f64,
    /// Yaw (rad).
    pub yaw_rad: f64,
}

/// EKF_STATUS_REPORT: the estimator's health.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfStatus {
    /// EKF_STATUS_FLAGS bits.
    pub flags: u16,
    /// Velocity variance (normalised innovation test ratio, ArduPilot).
    pub velocity_variance: f64,
    /// Horizontal position variance.
    pub pos_horiz_variance: f64,
    /// Vertical position variance.
    pub pos_vert_variance: f64,
    /// Compass variance.
    pub compass_variance: f64,
    /// Terrain altitude variance.
    pub terrain_alt_variance: f64,
}

impl EkfStatus {
    /// EKF_GPS_GLITCHING: the EKF believes the GNSS input is faulty.
    #[must_use]
    pub fn gps_glitching(&self) -> bool {
        self.flags & 0x8000 != 0
    }
}

/// Where an inertial sample came from: a MAVLink message, or an autopilot's own flight
/// log (DataFlash IMU, ULog sensor_combined), which carries every sample the autopilot
/// logged. The monitor uses one source at a time, the best one heard: a flight log,
/// else HIGHRES_IMU, else SCALED_IMU, else RAW_IMU (the order of [`ImuSource::rank`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ImuSource {
    /// RAW_IMU (27): read as mG, ArduPilot's convention (ArduPilot fills RAW_IMU with
    /// the scaled values; a PX4 raw-ADC RAW_IMU would be misread, and PX4 sends
    /// HIGHRES_IMU, which wins).
    RawImu,
    /// SCALED_IMU (26): mG.
    ScaledImu,
    /// HIGHRES_IMU (105): m/s².
    HighresImu,
    /// An autopilot's flight log (ArduPilot DataFlash `IMU`, PX4 ULog
    /// `sensor_combined`): m/s², the log's primary IMU instance.
    FlightLog,
}

impl ImuSource {
    /// Preference: higher is better (flight log 3, HIGHRES_IMU 2, SCALED_IMU 1,
    /// RAW_IMU 0).
    #[must_use]
    pub fn rank(self) -> u8 {
        match self {
            Self::RawImu => 0,
            Self::ScaledImu => 1,
            Self::HighresImu => 2,
            Self::FlightLog => 3,
        }
    }

    /// The MAVLink message name (`flight-log IMU` for a log's own records).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::RawImu => "RAW_IMU",
            Self::ScaledImu => "SCALED_IMU",
            Self::HighresImu => "HIGHRES_IMU",
            Self::FlightLog => "flight-log IMU",
        }
    }
}

/// HIGHRES_IMU, SCALED_IMU or RAW_IMU: one accelerometer sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuRecord {
    /// The message it came from.
    pub source: ImuSource,
    /// The autopilot's stamp, µs since boot (`time_usec`, or `time_boot_ms` · 1000).
    pub time_us: VehicleUs,
    /// f: specific force in body FRD, m/s² (level at rest ≈ (0, 0, −9.81)).
    pub specific_force_frd_m_s2: [f64; 3],
}

/// ATTITUDE: the autopilot's attitude estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeRecord {
    /// The autopilot's stamp, µs since boot (`time_boot_ms` · 1000).
    pub time_us: VehicleUs,
    /// φ: roll of body FRD w.r.t. NED, rad.
    pub roll_rad: f64,
    /// θ: pitch, rad.
    pub pitch_rad: f64,
    /// ψ: yaw (heading from north, clockwise), rad.
    pub yaw_rad: f64,
}

/// SCALED_PRESSURE: static pressure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroRecord {
    /// The autopilot's stamp, µs since boot (`time_boot_ms` · 1000).
    pub time_us: VehicleUs,
    /// Absolute pressure, hPa.
    pub pressure_hpa: f64,
}

/// One validated telemetry item for the tick.
#[derive(Debug, Clone, PartialEq)]
pub enum Telemetry {
    /// HEARTBEAT.
    Heartbeat(Heartbeat),
    /// GPS_RAW_INT.
    GpsRaw(GpsRaw),
    /// GLOBAL_POSITION_INT.
    GlobalPosition(GlobalPosition),
    /// ADSB_VEHICLE.
    AdsbVehicle(AdsbVehicle),
    /// HOME_POSITION.
    HomePosition(HomePosition),
    /// GPS_GLOBAL_ORIGIN: the autopilot's local (EKF) origin.
    GlobalOrigin(GlobalOrigin),
    /// COMMAND_ACK.
    CommandAck(CommandAck),
    /// SIM_STATE.
    SimState(SimState),
    /// EKF_STATUS_REPORT.
    EkfStatus(EkfStatus),
    /// HIGHRES_IMU, SCALED_IMU or RAW_IMU.
    Imu(ImuRecord),
    /// ATTITUDE.
    Attitude(AttitudeRecord),
    /// SCALED_PRESSURE.
    Baro(BaroRecord),
    /// A COMMAND_LONG or COMMAND_INT addressed to the companion itself (the
    /// vehicle's system id, component [`COMPANION_COMPONENT_ID`]), from any sender
    /// on the vehicle's link (a GCS's command arrives through the autopilot's
    /// routing).
    CompanionCommand(CompanionCommand),
    /// A TIMESYNC request (`tc1` = 0) from the vehicle, broadcast or to the companion.
    TimesyncRequest(TimesyncRequest),
    /// PARAM_VALUE from the vehicle.
    ParamValue(ParamValue),
}

impl Telemetry {
    /// Short kind name (stable; used as a count key).
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Heartbeat(_) => "heartbeat",
            Self::GpsRaw(_) => "gps_raw",
            Self::GlobalPosition(_) => "global_position",
            Self::AdsbVehicle(_) => "adsb_vehicle",
            Self::HomePosition(_) => "home_position",
            Self::GlobalOrigin(_) => "global_origin",
            Self::CommandAck(_) => "command_ack",
            Self::SimState(_) => "sim_state",
            Self::EkfStatus(_) => "ekf_status",
            Self::Imu(i) => match i.source {
                ImuSource::HighresImu => "highres_imu",
                ImuSource::ScaledImu => "scaled_imu",
                ImuSource::RawImu => "raw_imu",
                ImuSource::FlightLog => "log_imu",
            },
            Self::Attitude(_) => "attitude",
            Self::Baro(_) => "scaled_pressure",
            Self::CompanionCommand(_) => "companion_command",
            Self::TimesyncRequest(_) => "timesync_request",
            Self::ParamValue(_) => "param_value",
        }
    }
}

/// One telemetry record with the time it comes at (µs; for a flight log, since the
/// autopilot's boot): what a source that is not a MAVLink link yields.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedTelemetry {
    /// When the record comes, µs.
    pub time_us: u64,
    /// The record.
    pub telemetry: Telemetry,
}
