//! Who is who on the link and what the companion says: system and component
//! identities, the commands it sends (and their MAV_CMD ids), the streams it asks for,
//! ArduCopter's modes, STATUSTEXT severities, GNSS_INTEGRITY's spoofing state and a
//! command's outcome.

/// Which system the decoder listens to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetSystem {
    /// Exactly this system id.
    Fixed(u8),
    /// The first system whose autopilot sends a HEARTBEAT (see [`Heartbeat::is_autopilot`](super::Heartbeat::is_autopilot)).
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
    /// MAV_CMD_DO_SET_MODE with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and a PX4 mode
    /// (param2 main mode, param3 sub mode: [`super::px4`]).
    SetPx4Mode(super::Px4Mode),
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
            Self::SetMode(_) | Self::SetPx4Mode(_) => MAV_CMD_DO_SET_MODE,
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
            Self::SetPx4Mode(m) => format!("DO_SET_MODE({})", m.name()),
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
