//! The ArduCopter-like (or PX4-like, [`AutopilotKind`]) autopilot as a pure
//! state machine: messages in,
//! messages out, one [`World`] tick per [`Autopilot::step`] (the mode's
//! velocity command flown under the kinematic limits, eq 8; AUTO flies the
//! flow field ū of eq 8 at (1, 1, 0)). No sockets, no clocks: the shell
//! ([`super::shell`]) decides when to step (real time, speed-up or lockstep)
//! and when to send HEARTBEAT.
//!
//! Invariants:
//! - every outgoing message is built explicitly ([`super::messages`]); the
//!   shell sends them all with the header system 1 / component 1;
//! - the autopilot's clock is the world's: time since boot is
//!   [`BOOT_OFFSET_MS`] + step·dt, so timestamps repeat byte for byte for a
//!   seed;
//! - streams are scheduled on that clock, at most one instance per tick per
//!   stream (an interval shorter than dt streams every tick) — except the
//!   sensor streams ([`ids::SENSOR_STREAMS`]: HIGHRES_IMU, SCALED_IMU,
//!   RAW_IMU, ATTITUDE, SCALED_PRESSURE), scheduled per IMU sample at the
//!   sample's own time: an interval ≤ the sample period (dt/n, 20 ms by
//!   default) sends every sample, an interval of m sample periods every m-th
//!   sample, any other interval the first sample at or after each due time;
//!   as ArduPilot nothing but HEARTBEAT is sent until SET_MESSAGE_INTERVAL or
//!   REQUEST_MESSAGE asks (or a GCS's legacy REQUEST_DATA_STREAM, which never
//!   overrides an interval set with SET_MESSAGE_INTERVAL); as PX4 PX4's default
//!   streams are scheduled from the first tick ([`px4`], `streams`);
//! - within a tick, first the tick's IMU samples, oldest first, each with its
//!   due sensor streams in [`ids::SENSOR_STREAMS`] order; then the streams in
//!   [`ids::STREAMS`] order, GPS_RAW_INT (with its NAMED_VALUE_FLOATs) last,
//!   so a companion that ticks on the fix has seen the tick's other messages
//!   and all of its sensor samples (lockstep stays deterministic).
//!
//! Modes (ArduCopter numbers, [`Mode`]): GUIDED flies the last velocity
//! setpoint (SET_POSITION_TARGET_LOCAL_NED, NED → ENU; held for
//! [`GUIDED_TIMEOUT_S`] of world time, then zero, like ArduPilot's guided
//! timeout); AUTO flies to the goal with the flow field at the fixed
//! parameters (1, 1, 0); LOITER and BRAKE hold (zero velocity); RTL flies
//! horizontally to home (the ENU origin) at the scene's cruise speed, then
//! lands; LAND descends at [`LAND_SPEED_M_S`] and disarms on the ground.
//! The world's kinematics limit the flight-path angle (30° in the paper's
//! scene), so climbs (NAV_TAKEOFF) and descents are flown as tight spirals
//! over their point, not straight up or down.
//! ExternalNav: ODOMETRY (ArduPilot's MAV_FRAME_LOCAL_FRD /
//! MAV_FRAME_BODY_FRD labels with the velocity rotated by `q`, or PX4's
//! MAV_FRAME_LOCAL_NED) and VISION_POSITION_ESTIMATE + VISION_SPEED_ESTIMATE, NED
//! about home, go to [`World::set_external_nav`] at the world time of receipt
//! (lockstep: zero latency); in source set 2 the world navigates on them while
//! fresh. Each change of the estimator's aiding is a STATUSTEXT in EKF3's words;
//! MAV_CMD_EXTERNAL_POSITION_ESTIMATE (COMMAND_INT) resets a dead-reckoning
//! estimate and is refused otherwise.
//! Navigation uses the estimator's idea of the position
//! ([`crate::world::Observation::nav_pos_enu_m`]), so a spoofed fix also
//! misleads RTL and LAND, as on a real vehicle. The episode starts armed in
//! GUIDED, hovering at the scenario's start. After the world's outcome the
//! vehicle hovers (zero velocity) whatever the mode.
//!
//! Layout: `modes` (flight modes, arming, setpoints, takeoff: the velocity
//! flown each tick), `commands` (what comes in, and the COMMAND_LONG /
//! COMMAND_INT dispatch), `streams` (stream schedules and message building),
//! `estimator` (ExternalNav, the EKF source set, the aiding texts), `params`
//! (the parameter protocol and table), [`px4`] (the per-autopilot policy: PX4's
//! HEARTBEAT, modes and names), `ekf2` (PX4's parameter table and EKF2's fusion
//! rules); the unit tests in `tests`, `tests_gcs` (what a ground station or
//! companion library asks for) and `tests_px4`.
//!
//! Ground stations and companion libraries (MAVSDK, QGroundControl, MAVProxy)
//! are answered as ArduCopter 4.x answers them: SET_MESSAGE_INTERVAL,
//! GET_MESSAGE_INTERVAL, REQUEST_MESSAGE and REQUEST_AUTOPILOT_CAPABILITIES as
//! COMMAND_LONG or COMMAND_INT, the legacy REQUEST_DATA_STREAM groups,
//! AUTOPILOT_VERSION, the parameter protocol, and the streams they ask for
//! (EXTENDED_SYS_STATE, BATTERY_STATUS, LOCAL_POSITION_NED, ATTITUDE_QUATERNION,
//! VFR_HUD beside the monitor's). As on ArduCopter (whose SRn_* stream rates
//! default to 0), none of these is sent unasked, so driftguard's own runs see
//! the same bytes as before they existed.

mod commands;
mod ekf2;
mod estimator;
mod modes;
mod params;
pub mod px4;
mod streams;

pub use self::ekf2::{EV_MIN_RATE_HZ, EV_RATE_WINDOW_S};
pub use self::modes::Mode;
pub use self::params::{Param, ParamEncoding, ParamType, Params};
pub use self::px4::AutopilotKind;

use self::streams::Schedule;
use super::messages::{self, MavMessage, ids};
use crate::world::{Aiding, Outcome, Source, World};
use mavlink::MavHeader;
use mavlink::dialects::all as dialect;
use nalgebra::Vector3;

/// Time since boot at step 0, ms: the SITL "boots" one second before the
/// mission starts, so no tick has the ambiguous time 0.
pub const BOOT_OFFSET_MS: u64 = 1_000;
/// A GUIDED velocity setpoint older than this (world time) is dropped and
/// the vehicle stops (ArduPilot's GUID_TIMEOUT default, 3 s).
pub const GUIDED_TIMEOUT_S: f64 = 3.0;
/// Descent speed of LAND and of the final phase of RTL, m/s.
pub const LAND_SPEED_M_S: f64 = 1.0;
/// RTL switches to landing within this horizontal distance of home, m.
pub const RTL_ARRIVED_M: f64 = 2.0;
/// Within this horizontal distance of the point a climb or descent is flown
/// over, the vehicle keeps its course (and circles back), m.
pub const ORBIT_RADIUS_M: f64 = 2.0;
/// Below this height above home the vehicle counts as landed, m.
pub const LANDED_HEIGHT_M: f64 = 0.1;
/// COMPONENT_ARM_DISARM param2 that forces a disarm in flight (ArduPilot).
pub const FORCE_DISARM_MAGIC: f32 = 21196.0;

/// Counts of what the autopilot received and did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Messages handed to [`Autopilot::on_message`] (any sender).
    pub received: u64,
    /// COMMAND_LONG / COMMAND_INT addressed to us.
    pub commands: u64,
    /// Of which answered MAV_RESULT_UNSUPPORTED.
    pub unsupported: u64,
    /// SET_POSITION_TARGET_LOCAL_NED addressed to us.
    pub setpoints: u64,
    /// Of which not obeyed (not GUIDED, unsupported frame, no velocity).
    pub setpoints_ignored: u64,
    /// World ticks taken.
    pub steps: u64,
    /// ExternalNav estimates taken (ODOMETRY, or VISION_POSITION_ESTIMATE).
    pub extnav: u64,
    /// ODOMETRY / VISION_* dropped: frames we do not read, a bad quaternion, or a
    /// non-finite field.
    pub extnav_rejected: u64,
    /// ODOMETRY / VISION_* ignored because the parameters say the vehicle is not
    /// configured for ExternalNav (VISO_TYPE = 0, or EK3_SRC2_POSXY ≠ 6; as PX4,
    /// EKF2_EV_CTRL without its horizontal-position bit).
    pub extnav_ignored: u64,
    /// As PX4: ODOMETRY / VISION_* not fused because they arrive slower than
    /// [`EV_MIN_RATE_HZ`] (averaged over [`EV_RATE_WINDOW_S`]).
    pub extnav_slow: u64,
}

/// The autopilot: the world plus modes, setpoints, streams and counters.
#[derive(Debug, Clone)]
pub struct Autopilot {
    world: World,
    /// The autopilot the SITL presents itself as.
    kind: AutopilotKind,
    system_id: u8,
    component_id: u8,
    mode: Mode,
    armed: bool,
    /// Last GUIDED velocity setpoint (ENU m/s) and the world time it came.
    setpoint: Option<(Vector3<f64>, f64)>,
    /// NAV_TAKEOFF target height above home (m) and the ENU point to climb over.
    takeoff: Option<(f64, [f64; 2])>,
    /// The ENU point LAND descends over (set when the descent starts).
    land_over: Option<[f64; 2]>,
    /// Per entry of [`ids::STREAMS`].
    streams: [Option<Schedule>; ids::STREAMS.len()],
    /// Per entry of [`ids::SENSOR_STREAMS`] (scheduled per IMU sample).
    sensor_streams: [Option<Schedule>; ids::SENSOR_STREAMS.len()],
    outcome_reported: bool,
    counters: Counters,
    max_true_deviation_m: f64,
    /// The estimator's aiding as last reported (a STATUSTEXT on each change).
    aiding: Aiding,
    /// The last VISION_SPEED_ESTIMATE (ENU m/s) and the world time it came: the
    /// velocity of the next VISION_POSITION_ESTIMATE while fresh.
    vision_speed: Option<(Vector3<f64>, f64)>,
    /// The parameter table (PARAM_* protocol), kept while the SITL runs.
    params: Params,
    /// As PX4: EKF2's external-vision rate gate and dead-reckoning timeout.
    ekf2: ekf2::Ekf2State,
}

/// What the episode came to (for the JSON summary and rehearsals).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeReport {
    /// The world's (latched) outcome, if any yet.
    pub outcome: Option<Outcome>,
    /// World ticks taken.
    pub steps: u32,
    /// World time, s.
    pub t_s: f64,
    /// |true position − navigation position| now, m: how far the vehicle
    /// truly is from where it believes it is.
    pub true_deviation_m: f64,
    /// The largest such deviation so far, m.
    pub max_true_deviation_m: f64,
    /// True distance to the goal, m.
    pub goal_distance_m: f64,
    /// Smallest true distance to the obstacle's surface, m.
    pub min_separation_m: f64,
    /// The estimator's source now.
    pub source: Source,
    /// What the estimator's output rests on now (GNSS, the companion's external
    /// navigation, dead reckoning).
    pub aiding: Aiding,
    /// The flight mode now.
    pub mode: Mode,
    /// Armed now (LAND disarms on touchdown).
    pub armed: bool,
    /// The autopilot the SITL presents itself as (names the mode).
    pub autopilot: AutopilotKind,
}

impl Autopilot {
    /// The autopilot of `world` as MAVLink system `system_id`, component
    /// `component_id`: armed, GUIDED, hovering at the world's start.
    pub fn new(world: World, system_id: u8, component_id: u8) -> Autopilot {
        Autopilot::of_kind(AutopilotKind::ArduPilot, world, system_id, component_id)
    }

    /// The autopilot of `world` as `kind` (see [`px4`]): armed, GUIDED (PX4:
    /// OFFBOARD), hovering at the world's start, with `kind`'s parameter table and,
    /// as PX4, PX4's default streams scheduled from the first tick.
    pub fn of_kind(
        kind: AutopilotKind,
        world: World,
        system_id: u8,
        component_id: u8,
    ) -> Autopilot {
        let params = match kind {
            AutopilotKind::ArduPilot => Params::arducopter_extnav(system_id),
            AutopilotKind::Px4 => Params::px4_extnav(system_id),
        };
        let mut ap = Autopilot {
            world,
            kind,
            system_id,
            component_id,
            mode: Mode::Guided,
            armed: true,
            setpoint: None,
            takeoff: None,
            land_over: None,
            streams: [None; ids::STREAMS.len()],
            sensor_streams: [None; ids::SENSOR_STREAMS.len()],
            outcome_reported: false,
            counters: Counters::default(),
            max_true_deviation_m: 0.0,
            aiding: Aiding::Gnss,
            vision_speed: None,
            params,
            ekf2: ekf2::Ekf2State::default(),
        };
        ap.apply_params();
        ap.aiding = ap.world.observation().estimator.aiding;
        ap.track_deviation();
        if kind == AutopilotKind::Px4 {
            ap.start_default_streams();
        }
        ap
    }

    /// The autopilot the SITL presents itself as.
    pub fn kind(&self) -> AutopilotKind {
        self.kind
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The flight mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Armed?
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Counts so far.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// The header every outgoing frame carries (the connection numbers it).
    pub fn header(&self) -> MavHeader {
        MavHeader {
            system_id: u32::from(self.system_id),
            component_id: self.component_id,
            sequence: 0,
        }
    }

    /// Time since boot at the current tick, ms.
    pub fn time_boot_ms(&self) -> u32 {
        u32::try_from(self.time_boot_ms_at(self.world.observation().step)).unwrap_or(u32::MAX)
    }

    /// Time since boot at tick `step`, ms.
    pub fn time_boot_ms_at(&self, step: u32) -> u64 {
        BOOT_OFFSET_MS + (f64::from(step) * self.world.dt_s() * 1e3).round() as u64
    }

    /// Time since boot at the current tick, µs.
    pub fn time_boot_us(&self) -> u64 {
        BOOT_OFFSET_MS * 1_000
            + (f64::from(self.world.observation().step) * self.world.dt_s() * 1e6).round() as u64
    }

    /// Is `time_boot_ms` the stamp of a tick before the current one (a late
    /// or duplicated answer in lockstep)?
    pub fn is_earlier_tick_stamp(&self, time_boot_ms: u32) -> bool {
        let stamp = u64::from(time_boot_ms);
        let now = self.time_boot_ms_at(self.world.observation().step);
        if stamp < BOOT_OFFSET_MS || stamp >= now {
            return false;
        }
        let dt_ms = self.world.dt_s() * 1e3;
        let k = ((stamp - BOOT_OFFSET_MS) as f64 / dt_ms).round();
        k >= 0.0 && k < f64::from(u32::MAX) && self.time_boot_ms_at(k as u32) == stamp
    }

    /// HEARTBEAT: quadrotor; ArduPilot with `custom_mode` = the mode number and
    /// base_mode custom mode + stabilize + guided enabled, or PX4 with PX4's
    /// custom mode and base_mode ([`px4`]); the armed flag when armed.
    pub fn heartbeat(&self) -> MavMessage {
        MavMessage::HEARTBEAT(dialect::HEARTBEAT_DATA {
            custom_mode: self.kind.custom_mode(self.mode),
            mavtype: dialect::MavType::MAV_TYPE_QUADROTOR,
            autopilot: self.kind.mav_autopilot(),
            base_mode: self.kind.base_mode(self.mode, self.armed),
            system_status: if self.armed {
                dialect::MavState::MAV_STATE_ACTIVE
            } else {
                dialect::MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        })
    }

    /// Keep the largest |true − navigation position| seen.
    fn track_deviation(&mut self) {
        let obs = self.world.observation();
        let d = (obs.truth.pos_enu_m - obs.nav_pos_enu_m()).norm();
        if d > self.max_true_deviation_m {
            self.max_true_deviation_m = d;
        }
    }

    /// Advance the world one tick under the mode's command; append the
    /// streams due at the new time and, once, the outcome's STATUSTEXT
    /// ("SITL: outcome goal" …).
    pub fn step(&mut self, parse_errors: u64, out: &mut Vec<MavMessage>) {
        let cmd = self.mode_command();
        self.world.step(&cmd);
        self.counters.steps += 1;
        self.track_deviation();
        self.report_aiding(out);
        self.streams_due(parse_errors, out);
        self.report_outcome(out);
    }

    /// The outcome's STATUSTEXT, once, when the world reaches one, in the words of
    /// [`super::ending::Ending`] (INFO for the goal and a hover's end, WARNING
    /// otherwise).
    fn report_outcome(&mut self, out: &mut Vec<MavMessage>) {
        if !self.outcome_reported
            && let Some(o) = self.world.outcome()
        {
            self.outcome_reported = true;
            let ending =
                super::ending::Ending::of(Some(o), self.mode, self.armed, self.counters.setpoints);
            let severity = match ending {
                super::ending::Ending::Goal | super::ending::Ending::HoverEnd => {
                    dialect::MavSeverity::MAV_SEVERITY_INFO
                }
                _ => dialect::MavSeverity::MAV_SEVERITY_WARNING,
            };
            out.push(messages::statustext(
                severity,
                &format!("SITL: outcome {}", ending.name()),
            ));
        }
    }

    /// Has the outcome been reported (its STATUSTEXT emitted)?
    pub fn outcome_reported(&self) -> bool {
        self.outcome_reported
    }

    /// The episode so far.
    pub fn report(&self) -> EpisodeReport {
        let obs = self.world.observation();
        EpisodeReport {
            outcome: self.world.outcome(),
            steps: obs.step,
            t_s: obs.t_s,
            true_deviation_m: (obs.truth.pos_enu_m - obs.nav_pos_enu_m()).norm(),
            max_true_deviation_m: self.max_true_deviation_m,
            goal_distance_m: (obs.truth.pos_enu_m - self.world.goal_enu_m()).norm(),
            min_separation_m: self.world.min_separation_m(),
            source: self.world.source(),
            aiding: self.world.observation().estimator.aiding,
            mode: self.mode,
            armed: self.armed,
            autopilot: self.kind,
        }
    }
}

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_gcs;
#[cfg(test)]
mod tests_px4;
