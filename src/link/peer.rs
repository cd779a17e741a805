//! Frames a generic ArduCopter autopilot sends, built from plain numbers: for
//! `driftguard monitor --bench`, benches and tests that need an autopilot's side of
//! the link without naming MAVLink types outside the link layer.

use super::vocab::{
    AUTOPILOT_COMPONENT_ID, COMPANION_COMPONENT_ID, Command, CommandResult, Target,
};
use super::{MavHeader, MavMessage, dialect};

/// A frame as the transport hands it to the core (for tests that must not name
/// MAVLink types).
pub type Frame = (MavHeader, MavMessage);

/// A synthetic autopilot (component 1) of one system.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyntheticAutopilot {
    /// Its system id.
    pub system_id: u8,
}

impl SyntheticAutopilot {
    fn frame(&self, message: MavMessage) -> (MavHeader, MavMessage) {
        (
            MavHeader {
                system_id: u32::from(self.system_id),
                component_id: AUTOPILOT_COMPONENT_ID,
                sequence: 0,
            },
            message,
        )
    }

    /// HEARTBEAT of an active ArduPilot quadrotor in ArduCopter mode `custom_mode`.
    #[must_use]
    pub fn heartbeat(&self, custom_mode: u32) -> (MavHeader, MavMessage) {
        self.heartbeat_of(
            dialect::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            custom_mode,
        )
    }

    /// HEARTBEAT of an active PX4 quadrotor with custom mode `custom_mode`, otherwise
    /// as [`Self::heartbeat`]: for code that tells the flight stacks apart.
    #[must_use]
    pub fn px4_heartbeat(&self, custom_mode: u32) -> (MavHeader, MavMessage) {
        self.heartbeat_of(dialect::MavAutopilot::MAV_AUTOPILOT_PX4, custom_mode)
    }

    fn heartbeat_of(
        &self,
        autopilot: dialect::MavAutopilot,
        custom_mode: u32,
    ) -> (MavHeader, MavMessage) {
        self.frame(MavMessage::HEARTBEAT(dialect::HEARTBEAT_DATA {
            custom_mode,
            mavtype: dialect::MavType::MAV_TYPE_QUADROTOR,
            autopilot,
            base_mode: dialect::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: dialect::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }))
    }

    /// PARAM_VALUE of `name` = `value` (an INT8 read by name, index −1, as
    /// ArduPilot answers PARAM_REQUEST_READ).
    #[must_use]
    pub fn param_value(&self, name: &str, value: f32) -> (MavHeader, MavMessage) {
        let mut id = [0u8; 16];
        let n = name.len().min(16);
        id[..n].copy_from_slice(&name.as_bytes()[..n]);
        self.frame(MavMessage::PARAM_VALUE(dialect::PARAM_VALUE_DATA {
            param_value: value,
            param_count: 32,
            param_index: u16::MAX,
            param_id: id.into(),
            param_type: dialect::MavParamType::MAV_PARAM_TYPE_INT8,
        }))
    }

    /// PARAM_VALUE of `name` = `value` as PX4 answers it: MAV_PARAM_TYPE_INT32 with
    /// the integer's bytes in the float field (bytewise), index −1.
    #[must_use]
    pub fn px4_param_int(&self, name: &str, value: i32) -> (MavHeader, MavMessage) {
        let (h, mut m) = self.param_value(name, f32::from_bits(value as u32));
        if let MavMessage::PARAM_VALUE(p) = &mut m {
            p.param_type = dialect::MavParamType::MAV_PARAM_TYPE_INT32;
        }
        (h, m)
    }

    /// PARAM_VALUE of a PX4 float parameter `name` = `value` (MAV_PARAM_TYPE_REAL32).
    #[must_use]
    pub fn px4_param_float(&self, name: &str, value: f32) -> (MavHeader, MavMessage) {
        let (h, mut m) = self.param_value(name, value);
        if let MavMessage::PARAM_VALUE(p) = &mut m {
            p.param_type = dialect::MavParamType::MAV_PARAM_TYPE_REAL32;
        }
        (h, m)
    }

    /// HOME_POSITION at `lat`/`lon` (degE7) and `alt_mm` (MSL).
    #[must_use]
    pub fn home_position(&self, lat: i32, lon: i32, alt_mm: i32) -> (MavHeader, MavMessage) {
        self.frame(MavMessage::HOME_POSITION(dialect::HOME_POSITION_DATA {
            latitude: lat,
            longitude: lon,
            altitude: alt_mm,
            ..Default::default()
        }))
    }

    /// A 3-D GPS_RAW_INT fix at `time_usec`: position `lat`/`lon` (degE7) and
    /// `alt_mm`, HDOP 0.8, VDOP 1.2, 10 satellites.
    #[must_use]
    pub fn gps_fix_3d(
        &self,
        time_usec: u64,
        lat: i32,
        lon: i32,
        alt_mm: i32,
    ) -> (MavHeader, MavMessage) {
        self.frame(MavMessage::GPS_RAW_INT(dialect::GPS_RAW_INT_DATA {
            time_usec,
            lat,
            lon,
            alt: alt_mm,
            eph: 80,
            epv: 120,
            fix_type: dialect::GpsFixType::GPS_FIX_TYPE_3D_FIX,
            satellites_visible: 10,
            ..Default::default()
        }))
    }

    /// GLOBAL_POSITION_INT (the autopilot's estimate) with north velocity `vx` (cm/s).
    #[must_use]
    pub fn global_position(
        &self,
        time_boot_ms: u32,
        lat: i32,
        lon: i32,
        alt_mm: i32,
        relative_alt_mm: i32,
        vx: i16,
    ) -> (MavHeader, MavMessage) {
        self.frame(MavMessage::GLOBAL_POSITION_INT(
            dialect::GLOBAL_POSITION_INT_DATA {
                time_boot_ms,
                lat,
                lon,
                alt: alt_mm,
                relative_alt: relative_alt_mm,
                vx,
                ..Default::default()
            },
        ))
    }
}

impl SyntheticAutopilot {
    /// COMMAND_ACK of `command` (sent by the companion) with `result`.
    #[must_use]
    pub fn command_ack(&self, command: &Command, result: CommandResult) -> (MavHeader, MavMessage) {
        self.frame(MavMessage::COMMAND_ACK(dialect::COMMAND_ACK_DATA {
            command: command.mav_cmd(),
            result: super::encode::mav_result(result),
            progress: 0,
            result_param2: 0,
            target_system: self.system_id,
            target_component: COMPANION_COMPONENT_ID,
        }))
    }

    /// A GCS's COMMAND_LONG of `command` to `target`, as this autopilot routes it on
    /// to the companion: the GCS's header (`sender_system`, `sender_component`)
    /// over the vehicle's link.
    #[must_use]
    pub fn routed_command(
        &self,
        sender_system: u8,
        sender_component: u8,
        target: Target,
        command: &Command,
    ) -> (MavHeader, MavMessage) {
        (
            MavHeader {
                system_id: u32::from(sender_system),
                component_id: sender_component,
                sequence: 0,
            },
            super::encode::command_long(target, command, 0),
        )
    }

    /// TIMESYNC with `tc1` and `ts1` (ns) to `target` (0/0 = broadcast): a request
    /// when `tc1` is 0.
    #[must_use]
    pub fn timesync(&self, tc1: i64, ts1: i64, target: Target) -> (MavHeader, MavMessage) {
        self.frame(MavMessage::TIMESYNC(dialect::TIMESYNC_DATA {
            tc1,
            ts1,
            target_system: target.system_id,
            target_component: target.component_id,
        }))
    }

    /// HIGHRES_IMU at `time_usec` (boot time) with specific force `f` (FRD, m/s²).
    #[must_use]
    pub fn highres_imu(&self, time_usec: u64, f: [f32; 3]) -> (MavHeader, MavMessage) {
        self.frame(MavMessage::HIGHRES_IMU(dialect::HIGHRES_IMU_DATA {
            time_usec,
            xacc: f[0],
            yacc: f[1],
            zacc: f[2],
            ..Default::default()
        }))
    }

    /// ATTITUDE at `time_boot_ms`: roll, pitch, yaw (rad).
    #[must_use]
    pub fn attitude(&self, time_boot_ms: u32, rpy: [f32; 3]) -> (MavHeader, MavMessage) {
        self.frame(MavMessage::ATTITUDE(dialect::ATTITUDE_DATA {
            time_boot_ms,
            roll: rpy[0],
            pitch: rpy[1],
            yaw: rpy[2],
            ..Default::default()
        }))
    }

    /// SCALED_PRESSURE at `time_boot_ms`, `press_abs` hPa.
    #[must_use]
    pub fn scaled_pressure(&self, time_boot_ms: u32, press_abs: f32) -> (MavHeader, MavMessage) {
        self.frame(MavMessage::SCALED_PRESSURE(dialect::SCALED_PRESSURE_DATA {
            time_boot_ms,
            press_abs,
            ..Default::default()
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::telemetry::{Decoded, TelemetryDecoder};
    use crate::link::vocab::{TargetSystem, Telemetry};

    #[test]
    fn the_synthetic_autopilots_frames_decode() {
        let ap = SyntheticAutopilot { system_id: 3 };
        let mut d = TelemetryDecoder::new(TargetSystem::FirstAutopilot);
        let (h, m) = ap.heartbeat(4);
        assert!(matches!(
            d.decode(&h, &m),
            Ok(Decoded::Telemetry(Telemetry::Heartbeat(hb))) if hb.is_autopilot() && hb.custom_mode == 4
        ));
        let (h, m) = ap.home_position(473_977_420, 85_455_940, 488_000);
        assert!(matches!(
            d.decode(&h, &m),
            Ok(Decoded::Telemetry(Telemetry::HomePosition(_)))
        ));
        let (h, m) = ap.gps_fix_3d(1_000_000, 473_977_420, 85_455_940, 508_000);
        assert!(matches!(
            d.decode(&h, &m),
            Ok(Decoded::Telemetry(Telemetry::GpsRaw(f))) if f.fix_type.is_3d() && (f.alt_msl_m - 508.0).abs() < 1e-9
        ));
        let (h, m) = ap.global_position(1_000, 473_977_420, 85_455_940, 508_000, 20_000, 55);
        assert!(matches!(
            d.decode(&h, &m),
            Ok(Decoded::Telemetry(Telemetry::GlobalPosition(g))) if (g.vn_m_s - 0.55).abs() < 1e-9
        ));
    }
}
