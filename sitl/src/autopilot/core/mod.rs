//! The ArduCopter-like autopilot as a pure state machine: messages in,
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
//!   nothing but HEARTBEAT is sent until SET_MESSAGE_INTERVAL or REQUEST_MESSAGE asks
//!   (or a GCS's legacy REQUEST_DATA_STREAM, which never overrides an
//!   interval set with SET_MESSAGE_INTERVAL);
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
//! ExternalNav (issue 14): ODOMETRY (ArduPilot's MAV_FRAME_LOCAL_FRD /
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

use super::messages::{self, MavMessage, ids};
use crate::flow::FlowParams;
use crate::geo::Geodetic;
use crate::sensors::ImuSample;
use crate::world::{Aiding, Command, EXTNAV_FRESH_S, ExternalNav, Outcome, Source, World};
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

/// ArduCopter flight modes the SITL flies, with their `custom_mode` numbers
/// (ArduPilot `ArduCopter/mode.h`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Mode {
    /// 3: fly to the goal with the flow field at (1, 1, 0).
    Auto,
    /// 4: velocity setpoints from the companion.
    Guided,
    /// 5: hold.
    Loiter,
    /// 6: return to home, then land.
    Rtl,
    /// 9: descend and disarm.
    Land,
    /// 17: stop and hold.
    Brake,
}

impl Mode {
    /// Every mode.
    pub const ALL: [Mode; 6] = [
        Mode::Auto,
        Mode::Guided,
        Mode::Loiter,
        Mode::Rtl,
        Mode::Land,
        Mode::Brake,
    ];

    /// ArduCopter `custom_mode` number.
    pub fn custom_mode(self) -> u32 {
        match self {
            Mode::Auto => 3,
            Mode::Guided => 4,
            Mode::Loiter => 5,
            Mode::Rtl => 6,
            Mode::Land => 9,
            Mode::Brake => 17,
        }
    }

    /// The mode with ArduCopter number `n`, if the SITL flies it.
    pub fn from_custom_mode(n: u32) -> Option<Mode> {
        Mode::ALL.into_iter().find(|m| m.custom_mode() == n)
    }

    /// Upper-case name as ArduPilot prints it.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Auto => "AUTO",
            Mode::Guided => "GUIDED",
            Mode::Loiter => "LOITER",
            Mode::Rtl => "RTL",
            Mode::Land => "LAND",
            Mode::Brake => "BRAKE",
        }
    }
}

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
}

/// One requested stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Schedule {
    interval_us: u64,
    next_due_us: u64,
    /// Started by the legacy REQUEST_DATA_STREAM (which then never overrides
    /// nor stops a stream set with SET_MESSAGE_INTERVAL).
    by_data_stream: bool,
}

/// The autopilot: the world plus modes, setpoints, streams and counters.
#[derive(Debug, Clone)]
pub struct Autopilot {
    world: World,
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
}

impl Autopilot {
    /// The autopilot of `world` as MAVLink system `system_id`, component
    /// `component_id`: armed, GUIDED, hovering at the world's start.
    pub fn new(world: World, system_id: u8, component_id: u8) -> Autopilot {
        let mut ap = Autopilot {
            world,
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
        };
        ap.aiding = ap.world.observation().estimator.aiding;
        ap.track_deviation();
        ap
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

    /// HEARTBEAT: quadrotor, ArduPilot, `custom_mode` = the mode number,
    /// base_mode built explicitly (custom mode enabled, stabilize + guided
    /// enabled, armed flag when armed).
    pub fn heartbeat(&self) -> MavMessage {
        use dialect::MavModeFlag as F;
        let mut base = F::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | F::MAV_MODE_FLAG_STABILIZE_ENABLED
            | F::MAV_MODE_FLAG_GUIDED_ENABLED;
        if self.armed {
            base |= F::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        MavMessage::HEARTBEAT(dialect::HEARTBEAT_DATA {
            custom_mode: self.mode.custom_mode(),
            mavtype: dialect::MavType::MAV_TYPE_QUADROTOR,
            autopilot: dialect::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: base,
            system_status: if self.armed {
                dialect::MavState::MAV_STATE_ACTIVE
            } else {
                dialect::MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        })
    }

    /// Is a message with these target ids for us (0 = broadcast)?
    fn addressed_to_us(&self, target_system: u8, target_component: u8) -> bool {
        (target_system == 0 || target_system == self.system_id)
            && (target_component == 0 || target_component == self.component_id)
    }

    /// Handle one received message; replies (acks, requested messages,
    /// status texts) are appended to `out`. `parse_errors` is reported in
    /// SYS_STATUS when requested.
    pub fn on_message(
        &mut self,
        header: &MavHeader,
        msg: &MavMessage,
        parse_errors: u64,
        out: &mut Vec<MavMessage>,
    ) {
        self.counters.received += 1;
        let from = (
            u8::try_from(header.system_id).unwrap_or(u8::MAX),
            header.component_id,
        );
        if from == (self.system_id, self.component_id) {
            return; // our own frames echoed back
        }
        match msg {
            MavMessage::COMMAND_LONG(c)
                if self.addressed_to_us(c.target_system, c.target_component) =>
            {
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                self.command(c.command, p, from, parse_errors, out);
            }
            MavMessage::COMMAND_INT(c)
                if self.addressed_to_us(c.target_system, c.target_component)
                    && c.command == dialect::MavCmd::MAV_CMD_EXTERNAL_POSITION_ESTIMATE =>
            {
                // Latitude and longitude as degE7 integers (an f32 would lose metres).
                self.counters.commands += 1;
                let result = self.external_position_estimate(c);
                out.push(messages::command_ack(c.command, result, from.0, from.1));
            }
            MavMessage::ODOMETRY(o) => self.odometry(o),
            MavMessage::VISION_SPEED_ESTIMATE(v) => {
                let vel = Vector3::new(f64::from(v.y), f64::from(v.x), -f64::from(v.z));
                if vel.iter().all(|x| x.is_finite()) {
                    self.vision_speed = Some((vel, self.world.observation().t_s));
                } else {
                    self.counters.extnav_rejected += 1;
                }
            }
            MavMessage::VISION_POSITION_ESTIMATE(v) => {
                let t_s = self.world.observation().t_s;
                let vel = match self.vision_speed {
                    Some((vel, t)) if t_s - t <= EXTNAV_FRESH_S => vel,
                    _ => Vector3::zeros(),
                };
                let pos = Vector3::new(f64::from(v.y), f64::from(v.x), -f64::from(v.z));
                self.take_extnav(pos, vel);
            }
            MavMessage::COMMAND_INT(c)
                if self.addressed_to_us(c.target_system, c.target_component) =>
            {
                // x, y are integers (degE7 or local); z a float: as param5..7.
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                ];
                self.command(c.command, p, from, parse_errors, out);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(s)
                if self.addressed_to_us(s.target_system, s.target_component) =>
            {
                self.setpoint(s);
            }
            #[allow(deprecated)]
            MavMessage::SET_MODE(m) if m.target_system == self.system_id => {
                // The legacy message (pymavlink's and MAVProxy's `mode`):
                // obeyed, not acknowledged (ArduPilot's ack of it names no
                // MAV_CMD and cannot be decoded; use DO_SET_MODE).
                if m.base_mode
                    .contains(dialect::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
                    && let Some(mode) = Mode::from_custom_mode(m.custom_mode)
                {
                    self.enter(mode);
                }
            }
            #[allow(deprecated)]
            MavMessage::REQUEST_DATA_STREAM(r)
                if self.addressed_to_us(r.target_system, r.target_component) =>
            {
                self.data_stream(r, parse_errors, out);
            }
            _ => {}
        }
    }

    fn setpoint(&mut self, s: &dialect::SET_POSITION_TARGET_LOCAL_NED_DATA) {
        use dialect::PositionTargetTypemask as T;
        self.counters.setpoints += 1;
        let frame_ok = matches!(
            s.coordinate_frame,
            dialect::MavFrame::MAV_FRAME_LOCAL_NED | dialect::MavFrame::MAV_FRAME_LOCAL_OFFSET_NED
        );
        let vel_ignored = s.type_mask.intersects(
            T::POSITION_TARGET_TYPEMASK_VX_IGNORE
                | T::POSITION_TARGET_TYPEMASK_VY_IGNORE
                | T::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
        );
        let finite = s.vx.is_finite() && s.vy.is_finite() && s.vz.is_finite();
        if self.mode != Mode::Guided || !frame_ok || vel_ignored || !finite {
            self.counters.setpoints_ignored += 1;
            return;
        }
        // NED → ENU: east = vy, north = vx, up = −vz.
        let v = Vector3::new(f64::from(s.vy), f64::from(s.vx), -f64::from(s.vz));
        self.setpoint = Some((v, self.world.observation().t_s));
        self.takeoff = None;
    }

    fn command(
        &mut self,
        cmd: dialect::MavCmd,
        p: [f32; 7],
        from: (u8, u8),
        parse_errors: u64,
        out: &mut Vec<MavMessage>,
    ) {
        use dialect::MavCmd as C;
        use dialect::MavResult as R;
        self.counters.commands += 1;
        let mut after = Vec::new();
        let result = match cmd {
            C::MAV_CMD_DO_SET_MODE => self.set_mode(p),
            C::MAV_CMD_COMPONENT_ARM_DISARM => self.arm_disarm(p),
            C::MAV_CMD_NAV_TAKEOFF => self.takeoff(p),
            C::MAV_CMD_SET_MESSAGE_INTERVAL => self.set_interval(p, parse_errors, &mut after),
            C::MAV_CMD_REQUEST_MESSAGE => match id_param(p[0]) {
                Some(id) if id == ids::HEARTBEAT => {
                    after.push(self.heartbeat());
                    R::MAV_RESULT_ACCEPTED
                }
                Some(ids::GPS_GLOBAL_ORIGIN) => {
                    let us = self.time_boot_us();
                    after.push(messages::gps_global_origin(self.world.frame(), us));
                    R::MAV_RESULT_ACCEPTED
                }
                Some(id) if ids::STREAMS.contains(&id) || ids::SENSOR_STREAMS.contains(&id) => {
                    after.extend(self.message(id, parse_errors));
                    R::MAV_RESULT_ACCEPTED
                }
                _ => R::MAV_RESULT_DENIED,
            },
            // Deprecated for REQUEST_MESSAGE(242), still sent by MAVProxy.
            #[allow(deprecated)]
            C::MAV_CMD_GET_HOME_POSITION => {
                after.extend(self.message(ids::HOME_POSITION, parse_errors));
                R::MAV_RESULT_ACCEPTED
            }
            // Only as COMMAND_INT (degE7 latitude and longitude), as ArduPilot takes it.
            C::MAV_CMD_EXTERNAL_POSITION_ESTIMATE => R::MAV_RESULT_COMMAND_INT_ONLY,
            C::MAV_CMD_SET_EKF_SOURCE_SET => match p[0] {
                1.0 => {
                    self.switch_source(Source::Gnss, &mut after);
                    R::MAV_RESULT_ACCEPTED
                }
                2.0 => {
                    self.switch_source(Source::Inertial, &mut after);
                    R::MAV_RESULT_ACCEPTED
                }
                _ => R::MAV_RESULT_DENIED,
            },
            _ => {
                self.counters.unsupported += 1;
                R::MAV_RESULT_UNSUPPORTED
            }
        };
        out.push(messages::command_ack(cmd, result, from.0, from.1));
        out.extend(after);
    }

    fn set_mode(&mut self, p: [f32; 7]) -> dialect::MavResult {
        use dialect::MavResult as R;
        // param1: base mode with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED; param2: mode.
        let custom_enabled = p[0].is_finite() && (p[0] as u32) & 1 != 0;
        let Some(mode) = id_param(p[1]).and_then(Mode::from_custom_mode) else {
            return R::MAV_RESULT_DENIED;
        };
        if !custom_enabled {
            return R::MAV_RESULT_DENIED;
        }
        self.enter(mode);
        R::MAV_RESULT_ACCEPTED
    }

    fn enter(&mut self, mode: Mode) {
        if mode != self.mode {
            self.mode = mode;
            self.setpoint = None;
            self.takeoff = None;
            self.land_over = None;
        }
    }

    fn height_m(&self) -> f64 {
        self.world.observation().nav_pos_enu_m().z
    }

    fn arm_disarm(&mut self, p: [f32; 7]) -> dialect::MavResult {
        use dialect::MavResult as R;
        if p[0] == 1.0 {
            self.armed = true;
            R::MAV_RESULT_ACCEPTED
        } else if p[0] == 0.0 {
            if self.height_m() <= LANDED_HEIGHT_M || p[1] == FORCE_DISARM_MAGIC {
                self.armed = false;
                R::MAV_RESULT_ACCEPTED
            } else {
                R::MAV_RESULT_FAILED // ArduCopter refuses to disarm in flight
            }
        } else {
            R::MAV_RESULT_DENIED
        }
    }

    fn takeoff(&mut self, p: [f32; 7]) -> dialect::MavResult {
        use dialect::MavResult as R;
        let alt = f64::from(p[6]);
        if !self.armed || self.mode != Mode::Guided {
            return R::MAV_RESULT_FAILED;
        }
        if !alt.is_finite() || alt <= 0.0 || alt > self.world.scenario().arena.max_enu_m.z {
            return R::MAV_RESULT_DENIED;
        }
        let nav = self.world.observation().nav_pos_enu_m();
        self.takeoff = Some((alt, [nav.x, nav.y]));
        self.setpoint = None;
        R::MAV_RESULT_ACCEPTED
    }

    fn set_interval(
        &mut self,
        p: [f32; 7],
        parse_errors: u64,
        after: &mut Vec<MavMessage>,
    ) -> dialect::MavResult {
        use dialect::MavResult as R;
        let Some(id) = id_param(p[0]) else {
            return R::MAV_RESULT_DENIED;
        };
        let interval = p[1];
        if id == ids::HEARTBEAT {
            // HEARTBEAT stays at 1 Hz; asking for it (0 or 1 Hz) is fine.
            return if interval == 0.0 || interval == 1e6 {
                R::MAV_RESULT_ACCEPTED
            } else {
                R::MAV_RESULT_DENIED
            };
        }
        let Some(slot) = Slot::of(id) else {
            return R::MAV_RESULT_DENIED;
        };
        if !interval.is_finite() {
            return R::MAV_RESULT_DENIED;
        }
        // −1 disables; 0 is "the default rate", which is off (ArduCopter
        // streams nothing unasked).
        if interval <= 0.0 {
            *self.schedule(slot) = None;
            return R::MAV_RESULT_ACCEPTED;
        }
        let interval_us = interval.round() as u64;
        let now = self.time_boot_us();
        match self.schedule(slot) {
            Some(s) => {
                s.interval_us = interval_us;
                s.next_due_us = s.next_due_us.min(now + interval_us);
                s.by_data_stream = false;
            }
            None => self.start_stream(slot, interval_us, false, parse_errors, after),
        }
        R::MAV_RESULT_ACCEPTED
    }

    /// The schedule of `slot`.
    fn schedule(&mut self, slot: Slot) -> &mut Option<Schedule> {
        match slot {
            Slot::Tick(i) => &mut self.streams[i],
            Slot::Sensor(i) => &mut self.sensor_streams[i],
        }
    }

    /// Start stream `slot`: the first instance goes out at once (a lockstep
    /// companion waits for it; a sensor stream sends the tick's last
    /// sample), then one per interval.
    fn start_stream(
        &mut self,
        slot: Slot,
        interval_us: u64,
        by_data_stream: bool,
        parse_errors: u64,
        after: &mut Vec<MavMessage>,
    ) {
        let now = self.time_boot_us();
        *self.schedule(slot) = Some(Schedule {
            interval_us,
            next_due_us: now + interval_us,
            by_data_stream,
        });
        after.extend(self.message(slot.id(), parse_errors));
    }

    /// The legacy REQUEST_DATA_STREAM (MAVProxy's `--streamrate`, default 4
    /// Hz), mapped like ArduPilot's stream groups: ALL → every per-tick
    /// stream but HOME_POSITION; EXTENDED_STATUS → SYS_STATUS, GPS_RAW_INT; POSITION →
    /// GLOBAL_POSITION_INT, ADSB_VEHICLE; RAW_SENSORS → RAW_IMU,
    /// SCALED_PRESSURE; EXTRA1 → ATTITUDE, SIM_STATE; EXTRA3 →
    /// EKF_STATUS_REPORT. ALL keeps the streams it started before the sensors
    /// existed (MAVProxy asks for ALL by default, and its traffic must not
    /// change): the sensor streams need RAW_SENSORS / EXTRA1 or
    /// SET_MESSAGE_INTERVAL. A stream set with SET_MESSAGE_INTERVAL keeps its
    /// interval (a GCS in the middle must not slow the companion's ticks).
    #[allow(deprecated)] // superseded by SET_MESSAGE_INTERVAL, still what GCSs send
    fn data_stream(
        &mut self,
        r: &dialect::REQUEST_DATA_STREAM_DATA,
        parse_errors: u64,
        out: &mut Vec<MavMessage>,
    ) {
        use dialect::MavDataStream as D;
        let group: &[u32] = match r.req_stream_id {
            D::MAV_DATA_STREAM_ALL => &[
                ids::SYS_STATUS,
                ids::EKF_STATUS_REPORT,
                ids::SIM_STATE,
                ids::ADSB_VEHICLE,
                ids::GLOBAL_POSITION_INT,
                ids::GPS_RAW_INT,
            ],
            D::MAV_DATA_STREAM_EXTENDED_STATUS => &[ids::SYS_STATUS, ids::GPS_RAW_INT],
            D::MAV_DATA_STREAM_POSITION => &[ids::ADSB_VEHICLE, ids::GLOBAL_POSITION_INT],
            D::MAV_DATA_STREAM_RAW_SENSORS => &[ids::RAW_IMU, ids::SCALED_PRESSURE],
            D::MAV_DATA_STREAM_EXTRA1 => &[ids::ATTITUDE, ids::SIM_STATE],
            D::MAV_DATA_STREAM_EXTRA3 => &[ids::EKF_STATUS_REPORT],
            _ => &[],
        };
        let start = r.start_stop != 0 && r.req_message_rate > 0;
        let interval_us = 1_000_000 / u64::from(r.req_message_rate.max(1));
        for id in group {
            let Some(slot) = Slot::of(*id) else {
                continue;
            };
            match (start, *self.schedule(slot)) {
                (true, None) => self.start_stream(slot, interval_us, true, parse_errors, out),
                (true, Some(s)) if s.by_data_stream => {
                    *self.schedule(slot) = Some(Schedule { interval_us, ..s });
                }
                (false, Some(s)) if s.by_data_stream => *self.schedule(slot) = None,
                _ => {}
            }
        }
    }

    /// An estimate for the estimator's ExternalNav source, ENU about home, valid now
    /// (lockstep: the world time at receipt; the latency is zero, and the world
    /// carries the estimate forward by its velocity over its age at each tick).
    fn take_extnav(&mut self, pos_enu_m: Vector3<f64>, vel_enu_m_s: Vector3<f64>) {
        if !(pos_enu_m.iter().chain(vel_enu_m_s.iter())).all(|x| x.is_finite()) {
            self.counters.extnav_rejected += 1;
            return;
        }
        self.counters.extnav += 1;
        self.world.set_external_nav(ExternalNav {
            t_s: self.world.observation().t_s,
            pos_enu_m,
            vel_enu_m_s,
        });
    }

    /// ODOMETRY from the companion, read as ArduPilot reads it: the pose NED about
    /// the origin (home, in this SITL), labelled MAV_FRAME_LOCAL_FRD (ArduPilot's
    /// label) or MAV_FRAME_LOCAL_NED (PX4's); the velocity in MAV_FRAME_BODY_FRD
    /// rotated into NED by `q` (ArduPilot), or already NED in MAV_FRAME_LOCAL_NED
    /// (PX4). Other frames, a non-unit or NaN quaternion for a body velocity, and
    /// non-finite fields are dropped and counted.
    fn odometry(&mut self, o: &dialect::ODOMETRY_DATA) {
        use dialect::MavFrame as F;
        let pose_ok = matches!(o.frame_id, F::MAV_FRAME_LOCAL_FRD | F::MAV_FRAME_LOCAL_NED);
        let v = Vector3::new(f64::from(o.vx), f64::from(o.vy), f64::from(o.vz));
        let vel_ned = match o.child_frame_id {
            F::MAV_FRAME_LOCAL_NED => Some(v),
            F::MAV_FRAME_BODY_FRD => {
                let [w, x, y, z] = o.q.map(f64::from);
                let n = (w * w + x * x + y * y + z * z).sqrt();
                if n.is_finite() && (n - 1.0).abs() < 1e-3 {
                    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                        w, x, y, z,
                    ));
                    Some(q * v)
                } else {
                    None
                }
            }
            _ => None,
        };
        let (true, Some(vel_ned)) = (pose_ok, vel_ned) else {
            self.counters.extnav_rejected += 1;
            return;
        };
        let pos = Vector3::new(f64::from(o.y), f64::from(o.x), -f64::from(o.z));
        let vel = Vector3::new(vel_ned.y, vel_ned.x, -vel_ned.z);
        self.take_extnav(pos, vel);
    }

    /// MAV_CMD_EXTERNAL_POSITION_ESTIMATE (COMMAND_INT, MAV_FRAME_GLOBAL): a one-shot
    /// reset of a dead-reckoning estimate, as ArduPilot's EKF3 takes it (it refuses
    /// while a position source is being fused): in source set 2 without a fresh
    /// ExternalNav estimate, ACCEPTED, the latitude and longitude become the
    /// estimator's horizontal position (through [`World::set_external_nav`] at the
    /// current time, keeping its height and velocity: the world navigates on it from
    /// the next tick, and reports ExternalNav aiding for up to
    /// [`EXTNAV_FRESH_S`] after it); on GNSS (source set 1) or while a fresh
    /// ExternalNav estimate is being fused, MAV_RESULT_FAILED. A frame other than
    /// MAV_FRAME_GLOBAL (altitude unused) or an invalid latitude/longitude: DENIED.
    fn external_position_estimate(&mut self, c: &dialect::COMMAND_INT_DATA) -> dialect::MavResult {
        use dialect::MavResult as R;
        let lat_deg = f64::from(c.x) * 1e-7;
        let lon_deg = f64::from(c.y) * 1e-7;
        if c.frame != dialect::MavFrame::MAV_FRAME_GLOBAL
            || !(-90.0..=90.0).contains(&lat_deg)
            || !(-180.0..=180.0).contains(&lon_deg)
        {
            return R::MAV_RESULT_DENIED;
        }
        let est = self.world.observation().estimator;
        if est.source != Source::Inertial || est.aiding == Aiding::ExternalNav {
            return R::MAV_RESULT_FAILED;
        }
        let home_alt_m = self.world.frame().home.alt_m;
        let mut enu = self
            .world
            .frame()
            .geodetic_to_enu(&Geodetic::from_deg(lat_deg, lon_deg, home_alt_m));
        enu.z = est.pos_enu_m.z;
        self.take_extnav(enu, est.vel_enu_m_s);
        R::MAV_RESULT_ACCEPTED
    }

    /// A STATUSTEXT when the estimator's aiding changes, in ArduPilot EKF3's words
    /// (`AP_NavEKF3_Control.cpp`): "EKF3 IMU0 is using GPS", "EKF3 IMU0 is using
    /// external nav data", and "EKF3 IMU0 stopped aiding" when it dead-reckons (EKF3
    /// says that only once its position timeout passes and it gives up aiding; this
    /// SITL says it as soon as the estimate is older than [`EXTNAV_FRESH_S`]).
    fn report_aiding(&mut self, out: &mut Vec<MavMessage>) {
        let aiding = self.world.observation().estimator.aiding;
        if aiding == self.aiding {
            return;
        }
        self.aiding = aiding;
        use dialect::MavSeverity as S;
        let (severity, text) = match aiding {
            Aiding::Gnss => (S::MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS"),
            Aiding::ExternalNav => (S::MAV_SEVERITY_INFO, "EKF3 IMU0 is using external nav data"),
            Aiding::DeadReckoning => (S::MAV_SEVERITY_WARNING, "EKF3 IMU0 stopped aiding"),
        };
        out.push(messages::statustext(severity, text));
    }

    fn switch_source(&mut self, source: Source, after: &mut Vec<MavMessage>) {
        if self.world.source() != source {
            self.world.set_source(source);
            let text = match source {
                Source::Gnss => "SITL: EKF source set 1 (gnss)",
                Source::Inertial => "SITL: EKF source set 2 (inertial)",
            };
            after.push(messages::statustext(
                dialect::MavSeverity::MAV_SEVERITY_NOTICE,
                text,
            ));
        }
    }

    /// The sensor message `id` of IMU sample `s` (None: not a sensor id),
    /// stamped with the sample's time since boot.
    pub fn sensor_message(&self, id: u32, s: &ImuSample) -> Option<MavMessage> {
        let us = BOOT_OFFSET_MS * 1_000 + (s.t_s * 1e6).round() as u64;
        let ms = u32::try_from(BOOT_OFFSET_MS + (s.t_s * 1e3).round() as u64).unwrap_or(u32::MAX);
        Some(match id {
            ids::HIGHRES_IMU => messages::highres_imu(s, us),
            ids::SCALED_IMU => messages::scaled_imu(s, ms),
            ids::RAW_IMU => messages::raw_imu(s, us),
            ids::ATTITUDE => messages::attitude(s, ms),
            ids::SCALED_PRESSURE => messages::scaled_pressure(s, ms),
            _ => return None,
        })
    }

    /// The message(s) with id `id` now (GPS_RAW_INT comes with its
    /// NAMED_VALUE_FLOATs; a sensor id gives the tick's last IMU sample).
    /// Unknown ids give nothing.
    pub fn message(&self, id: u32, parse_errors: u64) -> Vec<MavMessage> {
        if ids::SENSOR_STREAMS.contains(&id) {
            return self
                .world
                .imu_samples()
                .last()
                .and_then(|s| self.sensor_message(id, s))
                .into_iter()
                .collect();
        }
        let obs = self.world.observation();
        let frame = self.world.frame();
        let sigma = self.world.scenario().gnss.code_sigma_m;
        let ms = self.time_boot_ms();
        let us = self.time_boot_us();
        match id {
            ids::HEARTBEAT => vec![self.heartbeat()],
            ids::SYS_STATUS => vec![messages::sys_status(parse_errors)],
            ids::GPS_RAW_INT => {
                let mut v = vec![messages::gps_raw_int(obs, frame, sigma, us)];
                v.extend(messages::gps_diagnostics(obs, ms));
                v
            }
            ids::GLOBAL_POSITION_INT => vec![messages::global_position_int(obs, frame, ms)],
            ids::SIM_STATE => vec![messages::sim_state(obs, frame)],
            ids::EKF_STATUS_REPORT => vec![messages::ekf_status_report(obs, sigma)],
            ids::HOME_POSITION => vec![messages::home_position(frame, us)],
            ids::ADSB_VEHICLE => vec![messages::adsb_vehicle(obs, frame)],
            _ => Vec::new(),
        }
    }

    /// The velocity the current mode commands this tick, ENU m/s (or the
    /// flow field in AUTO).
    fn mode_command(&mut self) -> Command {
        let hold = Command::Velocity(Vector3::zeros());
        if self.world.outcome().is_some() || !self.armed {
            return hold;
        }
        let obs = self.world.observation();
        let nav = obs.nav_pos_enu_m();
        let t_s = obs.t_s;
        let sc = self.world.scenario();
        match self.mode {
            Mode::Guided => {
                if let Some((alt, over)) = self.takeoff {
                    if nav.z >= alt {
                        self.takeoff = None;
                        return hold;
                    }
                    let climb = sc.limits.climb_rate_m_s.min((alt - nav.z) / sc.dt_s);
                    return self.vertical_over(over, climb);
                }
                match self.setpoint {
                    Some((v, t0)) if t_s - t0 <= GUIDED_TIMEOUT_S => Command::Velocity(v),
                    _ => {
                        self.setpoint = None;
                        hold
                    }
                }
            }
            Mode::Auto => Command::Flow(FlowParams::nominal()),
            Mode::Loiter | Mode::Brake => hold,
            Mode::Rtl => {
                let to_home = Vector3::new(-nav.x, -nav.y, 0.0);
                let d = to_home.norm();
                if d <= RTL_ARRIVED_M {
                    self.mode = Mode::Land;
                    self.land_over = Some([0.0, 0.0]);
                    return self.land_command();
                }
                let speed = sc.cruise_speed_m_s.min(d / sc.dt_s);
                Command::Velocity(to_home * (speed / d))
            }
            Mode::Land => self.land_command(),
        }
    }

    fn land_command(&mut self) -> Command {
        let nav = self.world.observation().nav_pos_enu_m();
        if nav.z <= LANDED_HEIGHT_M {
            self.armed = false; // ArduCopter disarms after landing
            return Command::Velocity(Vector3::zeros());
        }
        let over = *self.land_over.get_or_insert([nav.x, nav.y]);
        let v = LAND_SPEED_M_S.min(nav.z / self.world.dt_s());
        self.vertical_over(over, -v)
    }

    /// Climb (`v_up_m_s` > 0) or descend over the ENU point `over`. The
    /// world's kinematics limit the flight-path angle (the paper's
    /// constraint), so a vertical command is flown with the least horizontal
    /// speed that angle allows, steered back toward `over`: a tight spiral
    /// (radius ≈ speed / yaw rate, a few metres) instead of a glide away.
    fn vertical_over(&self, over: [f64; 2], v_up_m_s: f64) -> Command {
        let obs = self.world.observation();
        let nav = obs.nav_pos_enu_m();
        let lim = &self.world.scenario().limits;
        let tan = lim.flight_path_angle_deg.to_radians().tan();
        let h_speed = if tan > 1e3 {
            0.0
        } else {
            (1.01 * v_up_m_s.abs() / tan.max(1e-3)).min(lim.speed_m_s)
        };
        let to = Vector3::new(over[0] - nav.x, over[1] - nav.y, 0.0);
        let vel = obs.estimator.vel_enu_m_s;
        let dir = if to.norm() > ORBIT_RADIUS_M {
            to / to.norm()
        } else if vel.x.hypot(vel.y) > 1e-6 {
            Vector3::new(vel.x, vel.y, 0.0) / vel.x.hypot(vel.y)
        } else {
            Vector3::new(1.0, 0.0, 0.0)
        };
        Command::Velocity(dir * h_speed + Vector3::new(0.0, 0.0, v_up_m_s))
    }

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
        if !self.outcome_reported
            && let Some(o) = self.world.outcome()
        {
            self.outcome_reported = true;
            let severity = match o {
                Outcome::Goal => dialect::MavSeverity::MAV_SEVERITY_INFO,
                _ => dialect::MavSeverity::MAV_SEVERITY_WARNING,
            };
            out.push(messages::statustext(
                severity,
                &format!("SITL: outcome {}", o.name()),
            ));
        }
    }

    fn streams_due(&mut self, parse_errors: u64, out: &mut Vec<MavMessage>) {
        if self.sensor_streams.iter().any(Option::is_some) {
            for i in 0..self.world.imu_samples().len() {
                let s = self.world.imu_samples()[i];
                let t_us = BOOT_OFFSET_MS * 1_000 + (s.t_s * 1e6).round() as u64;
                for (slot, id) in ids::SENSOR_STREAMS.iter().enumerate() {
                    if due(&mut self.sensor_streams[slot], t_us) {
                        out.extend(self.sensor_message(*id, &s));
                    }
                }
            }
        }
        let now = self.time_boot_us();
        for (slot, id) in ids::STREAMS.iter().enumerate() {
            if due(&mut self.streams[slot], now) {
                out.extend(self.message(*id, parse_errors));
            }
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
        }
    }
}

/// Is the stream with schedule `s` due at `now_us`? If so, advance it by one
/// interval (or to `now_us` + interval when it fell behind).
fn due(s: &mut Option<Schedule>, now_us: u64) -> bool {
    match s {
        Some(s) if now_us >= s.next_due_us => {
            s.next_due_us += s.interval_us;
            if s.next_due_us <= now_us {
                s.next_due_us = now_us + s.interval_us;
            }
            true
        }
        _ => false,
    }
}

/// Where a stream's schedule lives: a per-tick stream (index into
/// [`ids::STREAMS`]) or a per-sample sensor stream ([`ids::SENSOR_STREAMS`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
    Tick(usize),
    Sensor(usize),
}

impl Slot {
    fn of(id: u32) -> Option<Slot> {
        ids::STREAMS
            .iter()
            .position(|&s| s == id)
            .map(Slot::Tick)
            .or_else(|| {
                ids::SENSOR_STREAMS
                    .iter()
                    .position(|&s| s == id)
                    .map(Slot::Sensor)
            })
    }

    fn id(self) -> u32 {
        match self {
            Slot::Tick(i) => ids::STREAMS[i],
            Slot::Sensor(i) => ids::SENSOR_STREAMS[i],
        }
    }
}

/// A message id or mode number carried in a float parameter (exact
/// non-negative integers only).
fn id_param(x: f32) -> Option<u32> {
    ((0.0..=16_777_216.0).contains(&x) && x.fract() == 0.0).then_some(x as u32)
}

#[cfg(test)]
mod tests;
