//! What comes in: [`Autopilot::on_message`] sorts each received message
//! by kind and addressee, and COMMAND_LONG / COMMAND_INT are answered with
//! one COMMAND_ACK each, before any message the command produces.
//!
//! Our own frames echoed back are ignored; a command addressed to another
//! system or component is ignored (0 is broadcast); an unknown command is
//! acknowledged MAV_RESULT_UNSUPPORTED and counted. PARAM_REQUEST_LIST,
//! PARAM_REQUEST_READ and PARAM_SET addressed to us go to the parameter
//! protocol (`params`), answered with PARAM_VALUE and no COMMAND_ACK. As PX4,
//! DO_SET_MODE and the legacy SET_MODE take PX4's custom modes ([`px4`]) and
//! MAV_CMD_SET_EKF_SOURCE_SET is UNSUPPORTED (PX4 has no EKF source sets).

use super::messages::{self, MavMessage, ids};
use super::{Autopilot, AutopilotKind, Mode, px4};
use mavlink::MavHeader;
use mavlink::dialects::all as dialect;

impl Autopilot {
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
            MavMessage::VISION_SPEED_ESTIMATE(v) => self.vision_speed(v),
            MavMessage::VISION_POSITION_ESTIMATE(v) => self.vision_position(v),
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
                    && let Some(mode) = match self.kind {
                        AutopilotKind::ArduPilot => Mode::from_custom_mode(m.custom_mode),
                        AutopilotKind::Px4 => px4::mode_from_px4_custom(m.custom_mode),
                    }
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
            MavMessage::PARAM_REQUEST_LIST(r)
                if self.addressed_to_us(r.target_system, r.target_component) =>
            {
                self.param_list(out);
            }
            MavMessage::PARAM_REQUEST_READ(r)
                if self.addressed_to_us(r.target_system, r.target_component) =>
            {
                self.param_read(r, out);
            }
            MavMessage::PARAM_SET(r)
                if self.addressed_to_us(r.target_system, r.target_component) =>
            {
                self.param_set(r, out);
            }
            _ => {}
        }
    }

    /// One COMMAND_LONG / COMMAND_INT (parameters as param1..7): its
    /// COMMAND_ACK to `from` goes to `out` first, then what it produced.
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
            C::MAV_CMD_DO_SET_MODE if self.kind == AutopilotKind::Px4 => self.set_mode_px4(p),
            C::MAV_CMD_DO_SET_MODE => self.set_mode(p),
            C::MAV_CMD_COMPONENT_ARM_DISARM => self.arm_disarm(p),
            C::MAV_CMD_NAV_TAKEOFF => self.takeoff(p),
            C::MAV_CMD_SET_MESSAGE_INTERVAL => self.set_interval(p, parse_errors, &mut after),
            C::MAV_CMD_REQUEST_MESSAGE => self.request_message(p, parse_errors, &mut after),
            // Deprecated for REQUEST_MESSAGE(MESSAGE_INTERVAL), still sent by GCSs.
            #[allow(deprecated)]
            C::MAV_CMD_GET_MESSAGE_INTERVAL => self.get_interval(p, &mut after),
            // Deprecated for REQUEST_MESSAGE(148), still sent by MAVSDK and QGroundControl.
            #[allow(deprecated)]
            C::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                after.push(self.autopilot_version());
                R::MAV_RESULT_ACCEPTED
            }
            // Deprecated for REQUEST_MESSAGE(242), still sent by MAVProxy.
            #[allow(deprecated)]
            C::MAV_CMD_GET_HOME_POSITION => {
                after.extend(self.message(ids::HOME_POSITION, parse_errors));
                R::MAV_RESULT_ACCEPTED
            }
            // Only as COMMAND_INT (degE7 latitude and longitude), as ArduPilot takes it.
            C::MAV_CMD_EXTERNAL_POSITION_ESTIMATE => R::MAV_RESULT_COMMAND_INT_ONLY,
            // ArduPilot's; PX4 has no source sets (EKF2_GPS_CTRL decides, see `ekf2`).
            C::MAV_CMD_SET_EKF_SOURCE_SET if self.kind == AutopilotKind::ArduPilot => {
                self.set_source_set(p, &mut after)
            }
            _ => {
                self.counters.unsupported += 1;
                R::MAV_RESULT_UNSUPPORTED
            }
        };
        out.push(messages::command_ack(cmd, result, from.0, from.1));
        out.extend(after);
    }
}

/// A message id or mode number carried in a float parameter (exact
/// non-negative integers only).
pub(super) fn id_param(x: f32) -> Option<u32> {
    ((0.0..=16_777_216.0).contains(&x) && x.fract() == 0.0).then_some(x as u32)
}
