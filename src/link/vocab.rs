//! The link's vocabulary: the mavlink-free types that the tick, the response policy,
//! the daemon and the evaluation speak — validated telemetry records in SI units,
//! the commands the companion sends, ArduCopter modes, STATUSTEXT severities,
//! GNSS_INTEGRITY's spoofing state and a command's outcome.
//!
//! Nothing here imports `mavlink`: the codec ([`super::telemetry`] decodes into these
//! types, [`super::encode`] encodes from them, [`super::command`] runs the command
//! protocol over them, [`super::tlog`] records frames) and the I/O
//! ([`super::transport`]) import this module, never the reverse. The numbers that
//! name MAVLink things (MAV_CMD ids, message ids, component ids) are plain integers
//! here; `encode`'s tests check them against the generated dialect.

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
    /// Receiver timestamp (µs, UNIX epoch or since boot; 0 = unknown).
    pub time_us: u64,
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
        time_us: u64,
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
    /// Timestamp (µs); 0 if not sent.
    pub time_us: u64,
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
    pub time_us: u64,
    /// f: specific force in body FRD, m/s² (level at rest ≈ (0, 0, −9.81)).
    pub specific_force_frd_m_s2: [f64; 3],
}

/// ATTITUDE: the autopilot's attitude estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeRecord {
    /// The autopilot's stamp, µs since boot (`time_boot_ms` · 1000).
    pub time_us: u64,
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
    pub time_us: u64,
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

/// Which system the decoder listens to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetSystem {
    /// Exactly this system id.
    Fixed(u8),
    /// The first system whose autopilot sends a HEARTBEAT (see [`Heartbeat::is_autopilot`]).
    FirstAutopilot,
}

/// MAV_COMP_ID_ONBOARD_COMPUTER: the companion's component id.
pub const COMPANION_COMPONENT_ID: u8 = 191;
/// MAV_COMP_ID_AUTOPILOT1: the flight controller's component id.
pub const AUTOPILOT_COMPONENT_ID: u8 = 1;

/// Who we are on the link: the header every outgoing frame carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Identity {
    /// Our system id (the vehicle's).
    pub system_id: u8,
    /// Our component id.
    pub component_id: u8,
}

impl Identity {
    /// The companion on the vehicle `system_id`: component 191.
    #[must_use]
    pub fn companion(system_id: u8) -> Self {
        Self {
            system_id,
            component_id: COMPANION_COMPONENT_ID,
        }
    }

    /// An autopilot (component 1) of system `system_id` (what the SITL is).
    #[must_use]
    pub fn autopilot(system_id: u8) -> Self {
        Self {
            system_id,
            component_id: AUTOPILOT_COMPONENT_ID,
        }
    }
}

/// The addressee of a command or setpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Target {
    /// Target system id.
    pub system_id: u8,
    /// Target component id (0 = all).
    pub component_id: u8,
}

impl Target {
    /// The autopilot (component 1) of `system_id`.
    #[must_use]
    pub fn autopilot(system_id: u8) -> Self {
        Self {
            system_id,
            component_id: AUTOPILOT_COMPONENT_ID,
        }
    }
}

/// ArduCopter flight modes and their `custom_mode` numbers
/// (ArduPilot `ArduCopter/mode.h`, `enum class Number`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum CopterMode {
    /// 0.
    Stabilize,
    /// 2.
    AltHold,
    /// 3.
    Auto,
    /// 4.
    Guided,
    /// 5.
    Loiter,
    /// 6.
    Rtl,
    /// 9.
    Land,
    /// 16.
    PosHold,
    /// 17.
    Brake,
    /// 21.
    SmartRtl,
}

impl CopterMode {
    /// All modes known here.
    pub const ALL: [Self; 10] = [
        Self::Stabilize,
        Self::AltHold,
        Self::Auto,
        Self::Guided,
        Self::Loiter,
        Self::Rtl,
        Self::Land,
        Self::PosHold,
        Self::Brake,
        Self::SmartRtl,
    ];

    /// The ArduCopter `custom_mode` number.
    #[must_use]
    pub fn custom_mode(self) -> u32 {
        match self {
            Self::Stabilize => 0,
            Self::AltHold => 2,
            Self::Auto => 3,
            Self::Guided => 4,
            Self::Loiter => 5,
            Self::Rtl => 6,
            Self::Land => 9,
            Self::PosHold => 16,
            Self::Brake => 17,
            Self::SmartRtl => 21,
        }
    }

    /// The mode with this `custom_mode` number, if known here.
    #[must_use]
    pub fn from_custom_mode(n: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.custom_mode() == n)
    }

    /// Upper-case name as ArduPilot and MAVProxy print it (`GUIDED`, `RTL`, …).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Stabilize => "STABILIZE",
            Self::AltHold => "ALT_HOLD",
            Self::Auto => "AUTO",
            Self::Guided => "GUIDED",
            Self::Loiter => "LOITER",
            Self::Rtl => "RTL",
            Self::Land => "LAND",
            Self::PosHold => "POSHOLD",
            Self::Brake => "BRAKE",
            Self::SmartRtl => "SMART_RTL",
        }
    }

    /// Parse a name, case-insensitively.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(name))
    }
}

/// A command the companion sends with COMMAND_LONG (mavlink-free description).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// MAV_CMD_SET_MESSAGE_INTERVAL: stream `message_id` every `interval_us`
    /// (−1 disables, 0 restores the default rate).
    SetMessageInterval {
        /// MAVLink message id.
        message_id: u32,
        /// Interval (µs).
        interval_us: i32,
    },
    /// MAV_CMD_REQUEST_MESSAGE: send `message_id` once.
    RequestMessage {
        /// MAVLink message id.
        message_id: u32,
    },
    /// MAV_CMD_DO_SET_MODE with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and an ArduCopter mode.
    SetMode(CopterMode),
    /// MAV_CMD_SET_EKF_SOURCE_SET (ArduPilot): 1 = primary (GNSS), 2, 3.
    SetEkfSourceSet {
        /// Source set number, 1 to 3.
        set: u8,
    },
}

/// MAV_CMD_DO_SET_MODE id.
pub const MAV_CMD_DO_SET_MODE: u32 = 176;
/// MAV_CMD_SET_MESSAGE_INTERVAL id.
pub const MAV_CMD_SET_MESSAGE_INTERVAL: u32 = 511;
/// MAV_CMD_REQUEST_MESSAGE id.
pub const MAV_CMD_REQUEST_MESSAGE: u32 = 512;
/// MAV_CMD_SET_EKF_SOURCE_SET id (ArduPilot dialect).
pub const MAV_CMD_SET_EKF_SOURCE_SET: u32 = 42007;

impl Command {
    /// The MAV_CMD id (what COMMAND_ACK.command echoes).
    #[must_use]
    pub fn command_id(&self) -> u32 {
        match self {
            Self::SetMessageInterval { .. } => MAV_CMD_SET_MESSAGE_INTERVAL,
            Self::RequestMessage { .. } => MAV_CMD_REQUEST_MESSAGE,
            Self::SetMode(_) => MAV_CMD_DO_SET_MODE,
            Self::SetEkfSourceSet { .. } => MAV_CMD_SET_EKF_SOURCE_SET,
        }
    }

    /// Short name for logs (`SET_EKF_SOURCE_SET(2)`, `DO_SET_MODE(RTL)`, …).
    #[must_use]
    pub fn describe(&self) -> String {
        match self {
            Self::SetMessageInterval {
                message_id,
                interval_us,
            } => format!("SET_MESSAGE_INTERVAL({message_id}, {interval_us} us)"),
            Self::RequestMessage { message_id } => format!("REQUEST_MESSAGE({message_id})"),
            Self::SetMode(m) => format!("DO_SET_MODE({})", m.name()),
            Self::SetEkfSourceSet { set } => format!("SET_EKF_SOURCE_SET({set})"),
        }
    }
}

/// The messages the monitor asks the autopilot to stream (ArduCopter streams nothing
/// but HEARTBEAT until asked), by name, so callers need no MAVLink ids.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Stream {
    /// GPS_RAW_INT (24): the receiver's fix — the tick's clock.
    GpsRawInt,
    /// GLOBAL_POSITION_INT (33): the autopilot's estimate.
    GlobalPositionInt,
    /// SYS_STATUS (1).
    SysStatus,
    /// SIM_STATE (108): ground truth (simulators only).
    SimState,
    /// EKF_STATUS_REPORT (193).
    EkfStatusReport,
    /// HOME_POSITION (242): usually requested once with [`Command::RequestMessage`].
    HomePosition,
    /// ADSB_VEHICLE (246): traffic.
    AdsbVehicle,
    /// HIGHRES_IMU (105): the preferred IMU (optional).
    HighresImu,
    /// SCALED_IMU (26): the IMU when HIGHRES_IMU is refused (optional).
    ScaledImu,
    /// RAW_IMU (27): the IMU when SCALED_IMU is refused too (optional).
    RawImu,
    /// ATTITUDE (30): paired with each IMU sample (optional).
    Attitude,
    /// SCALED_PRESSURE (29): the barometer (optional).
    ScaledPressure,
}

impl Stream {
    /// The MAVLink message id.
    #[must_use]
    pub fn message_id(self) -> u32 {
        // The MAVLink common message ids (checked against the dialect in `encode`).
        match self {
            Self::GpsRawInt => 24,
            Self::GlobalPositionInt => 33,
            Self::SysStatus => 1,
            Self::SimState => 108,
            Self::EkfStatusReport => 193,
            Self::HomePosition => 242,
            Self::AdsbVehicle => 246,
            Self::HighresImu => 105,
            Self::ScaledImu => 26,
            Self::RawImu => 27,
            Self::Attitude => 30,
            Self::ScaledPressure => 29,
        }
    }

    /// SET_MESSAGE_INTERVAL for this stream every `interval_us`.
    #[must_use]
    pub fn at_interval(self, interval_us: i32) -> Command {
        Command::SetMessageInterval {
            message_id: self.message_id(),
            interval_us,
        }
    }

    /// REQUEST_MESSAGE for one instance of this message.
    #[must_use]
    pub fn request_once(self) -> Command {
        Command::RequestMessage {
            message_id: self.message_id(),
        }
    }
}

/// RFC 5424 severities of STATUSTEXT.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Severity {
    /// System is unusable.
    Emergency,
    /// Action must be taken immediately.
    Alert,
    /// Critical conditions.
    Critical,
    /// Error conditions.
    Error,
    /// Warning conditions.
    Warning,
    /// Normal but significant.
    Notice,
    /// Informational.
    Info,
    /// Debug.
    Debug,
}

/// GPS_SPOOFING_STATE of GNSS_INTEGRITY.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SpoofingState {
    /// Unknown (not monitoring, e.g. warming up or link lost).
    Unknown,
    /// Monitored, nothing detected.
    NotSpoofed,
    /// Detected and mitigated (fallback acknowledged).
    Mitigated,
    /// Detected.
    Detected,
}

/// How a command ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Outcome {
    /// MAV_RESULT_ACCEPTED.
    Accepted,
    /// MAV_RESULT_DENIED or TEMPORARILY_REJECTED: the receiver refused it.
    Denied,
    /// MAV_RESULT_FAILED, CANCELLED or NOT_IN_CONTROL: tried and failed.
    Failed,
    /// MAV_RESULT_UNSUPPORTED (or only as COMMAND_INT / unsupported frame).
    Unsupported,
    /// No final ack after every attempt.
    TimedOut,
}

impl Outcome {
    /// The response policy should escalate (everything but accepted).
    #[must_use]
    pub fn needs_escalation(self) -> bool {
        self != Self::Accepted
    }

    /// Short name for reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Accepted => "accepted",
            Self::Denied => "denied",
            Self::Failed => "failed",
            Self::Unsupported => "unsupported",
            Self::TimedOut => "timed_out",
        }
    }
}

/// MAV_AUTOPILOT_PX4: the HEARTBEAT `autopilot` of a PX4 flight stack.
pub const MAV_AUTOPILOT_PX4: u8 = 12;
/// MAV_CMD_EXTERNAL_POSITION_ESTIMATE id (common.xml).
pub const MAV_CMD_EXTERNAL_POSITION_ESTIMATE: u32 = 43003;

/// Which ODOMETRY frame convention the vehicle's autopilot accepts (README,
/// "Connecting to a real autopilot"). The numbers sent are the same (NED about the
/// origin, velocity NED); only the frame labels and the quaternion differ.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OdometryFrames {
    /// ArduPilot: `frame_id` MAV_FRAME_LOCAL_FRD, `child_frame_id` MAV_FRAME_BODY_FRD
    /// (anything else is dropped by `GCS_MAVLINK::handle_odometry`), the position read
    /// as NED about the EKF origin, the velocity rotated by `q` into NED; `q` = the
    /// identity makes the "body" axes NED, so the NED velocity goes through unrotated.
    ArduPilot,
    /// PX4: `frame_id` = `child_frame_id` = MAV_FRAME_LOCAL_NED (pose and velocity
    /// north-aligned), `q` unknown (NaN in its first element).
    Px4,
}

impl OdometryFrames {
    /// The convention for a vehicle whose HEARTBEAT says `mav_autopilot`: PX4's for
    /// PX4 (12), ArduPilot's for everything else (ArduPilot, our SITL).
    #[must_use]
    pub fn for_autopilot(mav_autopilot: u8) -> Self {
        if mav_autopilot == MAV_AUTOPILOT_PX4 {
            Self::Px4
        } else {
            Self::ArduPilot
        }
    }
}

/// The companion's navigation estimate as the autopilot's ExternalNav source gets it
/// (ODOMETRY): north-east-down about the autopilot's local origin (ArduPilot: the EKF
/// origin; our SITL: home).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExternalNavNed {
    /// Time of the estimate, µs (the monitor's clock: the vehicle's GPS_RAW_INT time).
    pub time_us: u64,
    /// Position, NED metres about the origin.
    pub pos_ned_m: [f64; 3],
    /// Velocity, NED m/s.
    pub vel_ned_m_s: [f64; 3],
    /// 1-σ position uncertainty per NED axis, metres.
    pub pos_sigma_ned_m: [f64; 3],
    /// 1-σ velocity uncertainty per NED axis, m/s.
    pub vel_sigma_ned_m_s: [f64; 3],
    /// Incremented at each reset of the estimate (each new ExternalNav stream starts
    /// from a rollback), so the autopilot resets to it instead of fusing a jump.
    pub reset_counter: u8,
}

/// East-north-up → north-east-down (the same axes swapped, up negated).
#[must_use]
pub fn enu_to_ned(v: [f64; 3]) -> [f64; 3] {
    [v[1], v[0], -v[2]]
}

/// North-east-down → east-north-up (the inverse of [`enu_to_ned`]).
#[must_use]
pub fn ned_to_enu(v: [f64; 3]) -> [f64; 3] {
    [v[1], v[0], -v[2]]
}

/// Per-axis σ (no sign): ENU order → NED order.
fn sigma_enu_to_ned(s: [f64; 3]) -> [f64; 3] {
    [s[1], s[0], s[2]]
}

impl ExternalNavNed {
    /// The estimate from ENU about home, placed about the origin with home's own
    /// position in the autopilot's local frame (`home_local_ned_m`, HOME_POSITION's
    /// x, y, z: zero when home is the origin).
    #[must_use]
    pub fn from_enu_about_home(
        time_us: u64,
        pos_enu_m: [f64; 3],
        vel_enu_m_s: [f64; 3],
        pos_sigma_enu_m: [f64; 3],
        vel_sigma_enu_m_s: [f64; 3],
        home_local_ned_m: [f64; 3],
        reset_counter: u8,
    ) -> Self {
        let p = enu_to_ned(pos_enu_m);
        Self {
            time_us,
            pos_ned_m: [
                p[0] + home_local_ned_m[0],
                p[1] + home_local_ned_m[1],
                p[2] + home_local_ned_m[2],
            ],
            vel_ned_m_s: enu_to_ned(vel_enu_m_s),
            pos_sigma_ned_m: sigma_enu_to_ned(pos_sigma_enu_m),
            vel_sigma_ned_m_s: sigma_enu_to_ned(vel_sigma_enu_m_s),
            reset_counter,
        }
    }

    /// The position back in ENU about home (the inverse of [`Self::from_enu_about_home`]).
    #[must_use]
    pub fn pos_enu_about_home(&self, home_local_ned_m: [f64; 3]) -> [f64; 3] {
        ned_to_enu([
            self.pos_ned_m[0] - home_local_ned_m[0],
            self.pos_ned_m[1] - home_local_ned_m[1],
            self.pos_ned_m[2] - home_local_ned_m[2],
        ])
    }

    /// The horizontal 1-σ accuracy MAV_CMD_EXTERNAL_POSITION_ESTIMATE's param3 asks for:
    /// the larger of the north and east σ (ArduPilot sets both horizontal variances
    /// to its square), metres.
    #[must_use]
    pub fn horizontal_sigma_m(&self) -> f64 {
        self.pos_sigma_ned_m[0].max(self.pos_sigma_ned_m[1])
    }
}

/// WGS-84 semi-major axis (m) and first eccentricity squared.
const WGS84_A_M: f64 = 6_378_137.0;
const WGS84_E2: f64 = 6.694_379_990_141_3e-3;

/// The latitude and longitude (degrees) `north_m`, `east_m` from (`lat_deg`,
/// `lon_deg`) on the local tangent plane, with the WGS-84 radii of curvature at
/// `lat_deg` (meridian M, prime vertical N): Δφ = n/M, Δλ = e/(N cos φ). Good to
/// centimetres over the few kilometres a companion's estimate is from home.
#[must_use]
pub fn offset_lat_lon_deg(lat_deg: f64, lon_deg: f64, north_m: f64, east_m: f64) -> (f64, f64) {
    let phi = lat_deg.to_radians();
    let s2 = phi.sin().powi(2);
    let w = (1.0 - WGS84_E2 * s2).sqrt();
    let m = WGS84_A_M * (1.0 - WGS84_E2) / (w * w * w);
    let n = WGS84_A_M / w;
    let dlat = north_m / m;
    let dlon = east_m / (n * phi.cos().max(1e-9));
    (lat_deg + dlat.to_degrees(), lon_deg + dlon.to_degrees())
}

/// The north and east metres of (`lat_deg`, `lon_deg`) from (`lat0_deg`, `lon0_deg`)
/// on the tangent plane at the latter (the inverse of [`offset_lat_lon_deg`], with
/// the same WGS-84 radii of curvature).
#[must_use]
pub fn north_east_m(lat0_deg: f64, lon0_deg: f64, lat_deg: f64, lon_deg: f64) -> (f64, f64) {
    let phi = lat0_deg.to_radians();
    let s2 = phi.sin().powi(2);
    let w = (1.0 - WGS84_E2 * s2).sqrt();
    let m = WGS84_A_M * (1.0 - WGS84_E2) / (w * w * w);
    let n = WGS84_A_M / w;
    (
        (lat_deg - lat0_deg).to_radians() * m,
        (lon_deg - lon0_deg).to_radians() * n * phi.cos(),
    )
}
