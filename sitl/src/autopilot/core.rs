//! The ArduCopter-like autopilot as a pure state machine: messages in,
//! messages out, one [`World`] tick per [`Autopilot::step`]. No sockets, no
//! clocks: the shell ([`super::shell`]) decides when to step (real time,
//! speed-up or lockstep) and when to send HEARTBEAT.
//!
//! Invariants:
//! - every outgoing message is built explicitly ([`super::messages`]); the
//!   shell sends them all with the header system 1 / component 1;
//! - the autopilot's clock is the world's: time since boot is
//!   [`BOOT_OFFSET_MS`] + step·dt, so timestamps repeat byte for byte for a
//!   seed;
//! - streams are scheduled on that clock, at most one instance per tick per
//!   stream (an interval shorter than dt streams every tick); nothing but
//!   HEARTBEAT is sent until SET_MESSAGE_INTERVAL or REQUEST_MESSAGE asks;
//! - within a tick the streams go out in [`ids::STREAMS`] order, GPS_RAW_INT
//!   (with its NAMED_VALUE_FLOATs) last, so a companion that ticks on the fix
//!   has seen the tick's other messages.
//!
//! Modes (ArduCopter numbers, [`Mode`]): GUIDED flies the last velocity
//! setpoint (SET_POSITION_TARGET_LOCAL_NED, NED → ENU; held for
//! [`GUIDED_TIMEOUT_S`] of world time, then zero, like ArduPilot's guided
//! timeout); AUTO flies to the goal with the flow field at the fixed
//! parameters (1, 1, 0); LOITER and BRAKE hold (zero velocity); RTL flies
//! horizontally to home (the ENU origin) at the scene's cruise speed, then
//! lands; LAND descends at [`LAND_SPEED_M_S`] and disarms on the ground.
//! Navigation uses the estimator's idea of the position
//! ([`crate::world::Observation::nav_pos_enu_m`]), so a spoofed fix also
//! misleads RTL and LAND, as on a real vehicle. The episode starts armed in
//! GUIDED, hovering at the scenario's start. After the world's outcome the
//! vehicle hovers (zero velocity) whatever the mode.

use super::messages::{self, MavMessage, ids};
use crate::flow::FlowParams;
use crate::world::{Command, Outcome, Source, World};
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
pub const RTL_ARRIVED_M: f64 = 1.0;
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
}

/// One requested stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Schedule {
    interval_us: u64,
    next_due_us: u64,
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
    /// NAV_TAKEOFF target height above home, m.
    takeoff_alt_m: Option<f64>,
    /// Per entry of [`ids::STREAMS`].
    streams: [Option<Schedule>; ids::STREAMS.len()],
    outcome_reported: bool,
    counters: Counters,
    max_true_deviation_m: f64,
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
            takeoff_alt_m: None,
            streams: [None; ids::STREAMS.len()],
            outcome_reported: false,
            counters: Counters::default(),
            max_true_deviation_m: 0.0,
        };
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
        self.takeoff_alt_m = None;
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
                Some(id) if ids::STREAMS.contains(&id) => {
                    after.extend(self.message(id, parse_errors));
                    R::MAV_RESULT_ACCEPTED
                }
                _ => R::MAV_RESULT_DENIED,
            },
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
        if mode != self.mode {
            self.mode = mode;
            self.setpoint = None;
            self.takeoff_alt_m = None;
        }
        R::MAV_RESULT_ACCEPTED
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
        self.takeoff_alt_m = Some(alt);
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
        let Some(slot) = ids::STREAMS.iter().position(|&s| s == id) else {
            return R::MAV_RESULT_DENIED;
        };
        if !interval.is_finite() {
            return R::MAV_RESULT_DENIED;
        }
        // −1 disables; 0 is "the default rate", which is off (ArduCopter
        // streams nothing unasked).
        if interval <= 0.0 {
            self.streams[slot] = None;
            return R::MAV_RESULT_ACCEPTED;
        }
        let interval_us = interval.round() as u64;
        let now = self.time_boot_us();
        match &mut self.streams[slot] {
            Some(s) => {
                s.interval_us = interval_us;
                s.next_due_us = s.next_due_us.min(now + interval_us);
            }
            None => {
                // The first instance goes out at once (a lockstep companion
                // waits for it), then one per interval.
                self.streams[slot] = Some(Schedule {
                    interval_us,
                    next_due_us: now + interval_us,
                });
                after.extend(self.message(id, parse_errors));
            }
        }
        R::MAV_RESULT_ACCEPTED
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

    /// The message(s) with id `id` now (GPS_RAW_INT comes with its
    /// NAMED_VALUE_FLOATs). Unknown ids give nothing.
    pub fn message(&self, id: u32, parse_errors: u64) -> Vec<MavMessage> {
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
                if let Some(alt) = self.takeoff_alt_m {
                    if nav.z >= alt {
                        self.takeoff_alt_m = None;
                        return hold;
                    }
                    let climb = sc.limits.climb_rate_m_s.min((alt - nav.z) / sc.dt_s);
                    return Command::Velocity(Vector3::new(0.0, 0.0, climb));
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
                    return self.land_command(nav.z);
                }
                let speed = sc.cruise_speed_m_s.min(d / sc.dt_s);
                Command::Velocity(to_home * (speed / d))
            }
            Mode::Land => self.land_command(nav.z),
        }
    }

    fn land_command(&mut self, height_m: f64) -> Command {
        if height_m <= LANDED_HEIGHT_M {
            self.armed = false; // ArduCopter disarms after landing
            return Command::Velocity(Vector3::zeros());
        }
        let dt = self.world.dt_s();
        let v = LAND_SPEED_M_S.min((height_m - 0.0) / dt);
        Command::Velocity(Vector3::new(0.0, 0.0, -v))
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
        let now = self.time_boot_us();
        for (slot, id) in ids::STREAMS.iter().enumerate() {
            let due = match &mut self.streams[slot] {
                Some(s) if now >= s.next_due_us => {
                    s.next_due_us += s.interval_us;
                    if s.next_due_us <= now {
                        s.next_due_us = now + s.interval_us;
                    }
                    true
                }
                _ => false,
            };
            if due {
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
            mode: self.mode,
        }
    }
}

/// A message id or mode number carried in a float parameter (exact
/// non-negative integers only).
fn id_param(x: f32) -> Option<u32> {
    ((0.0..=16_777_216.0).contains(&x) && x.fract() == 0.0).then_some(x as u32)
}
