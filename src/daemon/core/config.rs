//! The core's configuration and its counts (re-exported by [`super`]).

use crate::link::command::CommandConfig;
use crate::link::vocab::TargetSystem;
use crate::monitor::Mode;

/// Requested stream intervals (µs); `None` = not requested.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamIntervals {
    /// GPS_RAW_INT: the tick's clock.
    pub gps_raw_int_us: Option<i32>,
    /// GLOBAL_POSITION_INT: the autopilot's estimate.
    pub global_position_int_us: Option<i32>,
    /// ADSB_VEHICLE: traffic (the obstacle).
    pub adsb_vehicle_us: Option<i32>,
    /// SIM_STATE: ground truth (simulators; a real autopilot ignores or refuses it).
    pub sim_state_us: Option<i32>,
    /// EKF_STATUS_REPORT.
    pub ekf_status_report_us: Option<i32>,
    /// The IMU (optional): HIGHRES_IMU, and if refused SCALED_IMU, then RAW_IMU.
    pub imu_us: Option<i32>,
    /// ATTITUDE (optional; paired with each IMU sample).
    pub attitude_us: Option<i32>,
    /// SCALED_PRESSURE (optional).
    pub scaled_pressure_us: Option<i32>,
}

/// Configuration of the core.
#[derive(Debug, Clone, PartialEq)]
pub struct CoreConfig {
    /// Fly or watch (fly sends a setpoint every tick).
    pub mode: Mode,
    /// Which system to follow.
    pub target: TargetSystem,
    /// Heartbeat timeout (µs).
    pub heartbeat_timeout_us: u64,
    /// Streams to request on connect.
    pub streams: StreamIntervals,
    /// Command protocol bounds.
    pub commands: CommandConfig,
    /// The response policy text (for the `started` line).
    pub response_text: String,
    /// Replaying a recording that driftguard did not make: nothing is asked of the
    /// autopilot (no stream requests), so nothing is reported about requests.
    pub passive: bool,
    /// Read the parameters this policy needs at connect and report whether its
    /// fallback can work (`readiness`): the live monitor's; `None` asks nothing
    /// (rehearsals, replays and tests keep their decision logs).
    pub readiness: Option<crate::monitor::Policy>,
}

/// Counts of the core.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CoreStats {
    /// Frames handed to [`Core::on_frame`](super::Core::on_frame).
    pub frames: u64,
    /// Telemetry items of the target system.
    pub telemetry: u64,
    /// Frames rejected by validation (NaN, range, time backwards).
    pub rejected: u64,
    /// Frames from other systems.
    pub other_system: u64,
    /// GNSS fixes dropped because the link was lost.
    pub fixes_while_lost: u64,
    /// GNSS fixes dropped because their stamp was implausible ([`VehicleClock`](crate::daemon::clock::VehicleClock)).
    pub implausible_stamps: u64,
    /// GNSS fixes dropped as repeats of the previous one (same stamp).
    pub repeated_stamps: u64,
    /// Re-synchronisations of the vehicle's clock (reboots, steps).
    pub time_resyncs: u64,
    /// IMU, ATTITUDE and SCALED_PRESSURE samples dropped because the link was lost.
    pub samples_while_lost: u64,
    /// Inertial samples dropped for their stamp (implausible, repeated, or 0), judged
    /// per message by its own [`VehicleClock`](crate::daemon::clock::VehicleClock) (never the fixes').
    pub sample_stamps_dropped: u64,
    /// Commands completed, by outcome: accepted.
    pub accepted: u64,
    /// Commands completed otherwise.
    pub not_accepted: u64,
    /// ODOMETRY messages queued for the vehicle (the ExternalNav stream).
    pub odometry_sent: u64,
    /// Ticks with an ExternalNav estimate that could not be streamed (vehicle or
    /// HOME_POSITION not known yet, link lost, or an estimate the encoder refused).
    pub odometry_skipped: u64,
    /// MAV_CMD_EXTERNAL_POSITION_ESTIMATE sent (one per ExternalNav stream).
    pub position_estimates_sent: u64,
    /// Of which answered ACCEPTED.
    pub position_estimates_accepted: u64,
    /// COMMAND_LONG / COMMAND_INT addressed to the companion (each answered with a
    /// COMMAND_ACK to its sender).
    pub companion_commands: u64,
    /// Of which re-admitted GNSS (MAV_CMD_SET_EKF_SOURCE_SET(1) after a rollback,
    /// answered ACCEPTED).
    pub gnss_resumes: u64,
    /// TIMESYNC requests of the vehicle answered.
    pub timesyncs_answered: u64,
    /// TIMESYNC requests before the first stamped fix (no clock to answer on).
    pub timesyncs_unanswered: u64,
}
