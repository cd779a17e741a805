//! Stream scheduling and message building: SET_MESSAGE_INTERVAL and the
//! legacy REQUEST_DATA_STREAM set the schedules, each tick sends what is due
//! on the autopilot's clock, and [`Autopilot::message`] builds a stream's
//! message on request.
//!
//! The per-tick streams ([`ids::STREAMS`]) send at most one instance per
//! tick; the sensor streams ([`ids::SENSOR_STREAMS`]) are due per IMU
//! sample, at the sample's own time. A stream starts with one instance at
//! once, then one per interval; a stream that falls behind restarts its
//! interval from now rather than sending a burst.

use super::commands::id_param;
use super::messages::{self, MavMessage, ids};
use super::{Autopilot, AutopilotKind, BOOT_OFFSET_MS};
use crate::sensors::ImuSample;
use crate::world::Aiding;
use mavlink::dialects::all as dialect;

/// The streams PX4 sends a ground-station link unasked, (id, rate Hz), at the rates
/// of PX4's MAVLINK_MODE_NORMAL (PX4-Autopilot `src/modules/mavlink/mavlink_main.cpp`,
/// `streams_mode_normal`: ALTITUDE 1, ATTITUDE 15, ATTITUDE_QUATERNION 10,
/// ADSB_VEHICLE 5, BATTERY_STATUS 0.5, ESTIMATOR_STATUS 0.5, EXTENDED_SYS_STATE 1,
/// GLOBAL_POSITION_INT 5, GPS_RAW_INT 5, HOME_POSITION 0.5, LOCAL_POSITION_NED 1,
/// SCALED_PRESSURE 1, SYS_STATUS 1, VFR_HUD 4), of those this SITL has. HIGHRES_IMU is
/// not among them: PX4 streams it on an onboard link (MAVLINK_MODE_ONBOARD, 50 Hz),
/// and SET_MESSAGE_INTERVAL starts it here as there.
pub const PX4_NORMAL_STREAMS: [(u32, f64); 14] = [
    (ids::SYS_STATUS, 1.0),
    (ids::EXTENDED_SYS_STATE, 1.0),
    (ids::BATTERY_STATUS, 0.5),
    (ids::HOME_POSITION, 0.5),
    (ids::ESTIMATOR_STATUS, 0.5),
    (ids::ALTITUDE, 1.0),
    (ids::ADSB_VEHICLE, 5.0),
    (ids::VFR_HUD, 4.0),
    (ids::LOCAL_POSITION_NED, 1.0),
    (ids::GLOBAL_POSITION_INT, 5.0),
    (ids::GPS_RAW_INT, 5.0),
    (ids::ATTITUDE, 15.0),
    (ids::ATTITUDE_QUATERNION, 10.0),
    (ids::SCALED_PRESSURE, 1.0),
];

/// One requested stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Schedule {
    interval_us: u64,
    next_due_us: u64,
    /// Started by the legacy REQUEST_DATA_STREAM (which then never overrides
    /// nor stops a stream set with SET_MESSAGE_INTERVAL).
    by_data_stream: bool,
}

impl Autopilot {
    /// MAV_CMD_SET_MESSAGE_INTERVAL (param1: the id, param2: the interval,
    /// µs; an interval ≤ 0 stops the stream). A stream it starts sends its
    /// first instance into `after` at once.
    pub(super) fn set_interval(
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
        let Some(slot) = self.slot(id) else {
            // ArduPilot's words (GCS_Common.cpp `set_message_interval`).
            after.push(messages::statustext(
                dialect::MavSeverity::MAV_SEVERITY_INFO,
                &format!("No ap_message for mavlink id ({id})"),
            ));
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

    /// The stream slot of `id`, if this autopilot streams it (ESTIMATOR_STATUS and
    /// ALTITUDE are PX4's, EKF_STATUS_REPORT is ArduPilot's).
    fn slot(&self, id: u32) -> Option<Slot> {
        let foreign: &[u32] = match self.kind {
            AutopilotKind::ArduPilot => &ids::PX4_ONLY,
            AutopilotKind::Px4 => &ids::ARDUPILOT_ONLY,
        };
        Slot::of(id).filter(|_| !foreign.contains(&id))
    }

    /// As PX4: the streams PX4 sends a ground-station link unasked
    /// ([`PX4_NORMAL_STREAMS`]), each due from the first tick.
    pub(super) fn start_default_streams(&mut self) {
        let now = self.time_boot_us();
        for (id, rate_hz) in PX4_NORMAL_STREAMS {
            if let Some(slot) = self.slot(id) {
                *self.schedule(slot) = Some(Schedule {
                    interval_us: (1e6 / rate_hz).round() as u64,
                    next_due_us: now,
                    by_data_stream: false,
                });
            }
        }
    }

    /// AUTOPILOT_VERSION as this autopilot.
    pub(super) fn autopilot_version(&self) -> MavMessage {
        match self.kind {
            AutopilotKind::ArduPilot => messages::autopilot_version(),
            AutopilotKind::Px4 => messages::px4_autopilot_version(),
        }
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

    /// MAV_CMD_REQUEST_MESSAGE (param1: the id): HEARTBEAT, AUTOPILOT_VERSION,
    /// GPS_GLOBAL_ORIGIN or the message of any stream, appended to `after`; other
    /// ids are DENIED.
    pub(super) fn request_message(
        &self,
        p: [f32; 7],
        parse_errors: u64,
        after: &mut Vec<MavMessage>,
    ) -> dialect::MavResult {
        use dialect::MavResult as R;
        match id_param(p[0]) {
            Some(id) if id == ids::HEARTBEAT => {
                after.push(self.heartbeat());
                R::MAV_RESULT_ACCEPTED
            }
            Some(ids::AUTOPILOT_VERSION) => {
                after.push(self.autopilot_version());
                R::MAV_RESULT_ACCEPTED
            }
            Some(ids::GPS_GLOBAL_ORIGIN) => {
                let us = self.time_boot_us();
                after.push(messages::gps_global_origin(self.world.frame(), us));
                R::MAV_RESULT_ACCEPTED
            }
            Some(id) if self.slot(id).is_some() => {
                after.extend(self.message(id, parse_errors));
                R::MAV_RESULT_ACCEPTED
            }
            _ => R::MAV_RESULT_DENIED,
        }
    }

    /// MAV_CMD_GET_MESSAGE_INTERVAL (param1: the id): MESSAGE_INTERVAL with the
    /// stream's interval (µs; HEARTBEAT 1 s; −1 when not streaming, as ArduPilot
    /// answers) into `after`, ACCEPTED; an id that cannot stream is FAILED.
    pub(super) fn get_interval(
        &mut self,
        p: [f32; 7],
        after: &mut Vec<MavMessage>,
    ) -> dialect::MavResult {
        use dialect::MavResult as R;
        let Some(id) = id_param(p[0]) else {
            return R::MAV_RESULT_FAILED;
        };
        let interval_us = if id == ids::HEARTBEAT {
            1_000_000
        } else if let Some(slot) = self.slot(id) {
            match self.schedule(slot) {
                Some(s) => i32::try_from(s.interval_us).unwrap_or(i32::MAX),
                None => -1,
            }
        } else {
            return R::MAV_RESULT_FAILED;
        };
        let msg_id = u16::try_from(id).unwrap_or(u16::MAX);
        after.push(messages::message_interval(msg_id, interval_us));
        R::MAV_RESULT_ACCEPTED
    }

    /// The legacy REQUEST_DATA_STREAM (MAVProxy's `--streamrate`, default 4
    /// Hz; QGroundControl's and Mission Planner's stream setup), mapped like
    /// ArduPilot's stream groups (`GCS_MAVLink_Parameters.cpp`): EXTENDED_STATUS →
    /// SYS_STATUS, GPS_RAW_INT; POSITION → GLOBAL_POSITION_INT, LOCAL_POSITION_NED,
    /// and ADSB_VEHICLE (ArduPilot's own ADSB group has no MAV_DATA_STREAM
    /// number); RAW_SENSORS → RAW_IMU, SCALED_PRESSURE; EXTRA1 → ATTITUDE,
    /// SIM_STATE; EXTRA2 → VFR_HUD; EXTRA3 → EKF_STATUS_REPORT, BATTERY_STATUS;
    /// ALL → every per-tick stream of those groups (not HOME_POSITION nor
    /// EXTENDED_SYS_STATE, which no group carries on ArduPilot either).
    /// ALL leaves the sensor streams out (MAVProxy asks for ALL by default and gets
    /// the per-tick streams only): the sensor streams need RAW_SENSORS / EXTRA1 or
    /// SET_MESSAGE_INTERVAL. A stream set with SET_MESSAGE_INTERVAL keeps its
    /// interval (a GCS in the middle must not slow the companion's ticks).
    /// `start_stop` 1 starts at `req_message_rate` (0 Hz stops), 0 stops, any
    /// other value is ignored, as ArduPilot does.
    #[allow(deprecated)] // superseded by SET_MESSAGE_INTERVAL, still what GCSs send
    pub(super) fn data_stream(
        &mut self,
        r: &dialect::REQUEST_DATA_STREAM_DATA,
        parse_errors: u64,
        out: &mut Vec<MavMessage>,
    ) {
        if r.start_stop > 1 {
            return;
        }
        let group = data_stream_group(r.req_stream_id);
        let start = r.start_stop == 1 && r.req_message_rate > 0;
        let interval_us = 1_000_000 / u64::from(r.req_message_rate.max(1));
        for id in group {
            let Some(slot) = self.slot(*id) else {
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

    /// Append the streams due this tick: each IMU sample's sensor streams,
    /// oldest sample first, then the per-tick streams in [`ids::STREAMS`] order.
    pub(super) fn streams_due(&mut self, parse_errors: u64, out: &mut Vec<MavMessage>) {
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
            ids::ATTITUDE_QUATERNION => messages::attitude_quaternion(s, ms),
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
            ids::SYS_STATUS => vec![messages::sys_status(parse_errors, self.sys_sensors())],
            ids::GPS_RAW_INT => {
                let mut v = vec![messages::gps_raw_int(obs, frame, sigma, us)];
                v.extend(messages::gps_diagnostics(obs, ms));
                v
            }
            // PX4's EKF2 publishes no global position while it is invalid.
            ids::GLOBAL_POSITION_INT if !self.position_valid() => Vec::new(),
            ids::GLOBAL_POSITION_INT => vec![messages::global_position_int(obs, frame, ms)],
            ids::SIM_STATE => vec![messages::sim_state(obs, frame)],
            ids::EKF_STATUS_REPORT => vec![messages::ekf_status_report(obs, sigma)],
            ids::HOME_POSITION => vec![messages::home_position(frame, us)],
            ids::ADSB_VEHICLE => vec![messages::adsb_vehicle(obs, frame)],
            ids::EXTENDED_SYS_STATE => vec![messages::extended_sys_state(self.landed_state())],
            ids::BATTERY_STATUS => vec![messages::battery_status()],
            ids::ESTIMATOR_STATUS => {
                let solution = messages::Ekf2Solution {
                    position_valid: self.position_valid(),
                    unaided_s: self.unaided_s(),
                    ev_noise_m: f64::from(self.params().get("EKF2_EVP_NOISE").unwrap_or(0.1)),
                };
                vec![messages::estimator_status(obs, sigma, solution, us)]
            }
            ids::ALTITUDE => {
                let last = self.world.imu_samples().last();
                vec![messages::altitude(obs, frame, last, us)]
            }
            ids::LOCAL_POSITION_NED => vec![messages::local_position_ned(obs, ms)],
            ids::VFR_HUD => {
                let last = self.world.imu_samples().last();
                vec![messages::vfr_hud(obs, frame, last, self.armed)]
            }
            _ => Vec::new(),
        }
    }
}

/// The streams of a REQUEST_DATA_STREAM group, in the order their first
/// instances go out (see [`Autopilot::data_stream`]).
#[allow(deprecated)] // MAV_DATA_STREAM is the legacy protocol's vocabulary
fn data_stream_group(stream: dialect::MavDataStream) -> &'static [u32] {
    use dialect::MavDataStream as D;
    match stream {
        D::MAV_DATA_STREAM_ALL => &[
            ids::SYS_STATUS,
            ids::BATTERY_STATUS,
            ids::EKF_STATUS_REPORT,
            ids::SIM_STATE,
            ids::ADSB_VEHICLE,
            ids::VFR_HUD,
            ids::LOCAL_POSITION_NED,
            ids::GLOBAL_POSITION_INT,
            ids::GPS_RAW_INT,
        ],
        D::MAV_DATA_STREAM_EXTENDED_STATUS => &[ids::SYS_STATUS, ids::GPS_RAW_INT],
        D::MAV_DATA_STREAM_POSITION => &[
            ids::ADSB_VEHICLE,
            ids::LOCAL_POSITION_NED,
            ids::GLOBAL_POSITION_INT,
        ],
        D::MAV_DATA_STREAM_RAW_SENSORS => &[ids::RAW_IMU, ids::SCALED_PRESSURE],
        D::MAV_DATA_STREAM_EXTRA1 => &[ids::ATTITUDE, ids::SIM_STATE],
        D::MAV_DATA_STREAM_EXTRA2 => &[ids::VFR_HUD],
        D::MAV_DATA_STREAM_EXTRA3 => &[ids::EKF_STATUS_REPORT, ids::BATTERY_STATUS],
        _ => &[],
    }
}

impl Autopilot {
    /// SYS_STATUS's variable flags: the fix, and ExternalNav configured / fused.
    fn sys_sensors(&self) -> messages::SysSensors {
        let obs = self.world.observation();
        messages::SysSensors {
            gps_fix: obs.gnss.solve.is_ok(),
            viso_enabled: match self.kind {
                AutopilotKind::ArduPilot => self.params().get("VISO_TYPE"),
                AutopilotKind::Px4 => self.params().get("EKF2_EV_CTRL"),
            }
            .is_some_and(|v| v != 0.0),
            viso_healthy: obs.estimator.aiding == Aiding::ExternalNav,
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
