//! The two seams between the link and the code above it, so that the daemon never
//! names a MAVLink type: [`Inbound`] (a received frame, as the transport or a tlog
//! hands it on) and [`Outbox`] (the messages to send, built from the
//! [vocabulary](super::vocab) by the [encoders](super::encode)).

use std::ops::Deref;

use super::encode::{self, EncodeError};
use super::tlog::TlogEntry;
use super::transport::Received;
use super::vocab::{
    Command, CommandResult, CompanionCommand, ExternalNavNed, OdometryFrames, Severity,
    SpoofingState, Target, TimesyncRequest,
};
use super::{MavHeader, MavMessage};

/// A received, parsed frame: its header and message. Implemented by what the
/// transport receives ([`Received`]), a tlog record ([`TlogEntry`]), and a
/// `(header, message)` pair (tests, benches, synthetic peers).
pub trait Inbound {
    /// Sender and sequence.
    fn header(&self) -> &MavHeader;
    /// The message.
    fn message(&self) -> &MavMessage;
}

impl Inbound for Received {
    fn header(&self) -> &MavHeader {
        &self.header
    }
    fn message(&self) -> &MavMessage {
        &self.message
    }
}

impl Inbound for TlogEntry {
    fn header(&self) -> &MavHeader {
        &self.header
    }
    fn message(&self) -> &MavMessage {
        &self.message
    }
}

impl Inbound for (MavHeader, MavMessage) {
    fn header(&self) -> &MavHeader {
        &self.0
    }
    fn message(&self) -> &MavMessage {
        &self.1
    }
}

/// Messages queued to send, in order. Reads as a slice of messages (tests inspect
/// it); the shell drains it onto the link.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outbox {
    messages: Vec<MavMessage>,
}

impl Deref for Outbox {
    type Target = [MavMessage];
    fn deref(&self) -> &[MavMessage] {
        &self.messages
    }
}

impl Outbox {
    /// An empty outbox with room for `n` messages.
    #[must_use]
    pub fn with_capacity(n: usize) -> Self {
        Self {
            messages: Vec::with_capacity(n),
        }
    }

    /// Drop everything queued.
    pub fn clear(&mut self) {
        self.messages.clear();
    }

    /// Take the queued messages in order, leaving the outbox empty.
    pub fn drain(&mut self) -> impl Iterator<Item = MavMessage> + '_ {
        self.messages.drain(..)
    }

    /// Queue a raw message (peers and tests; the daemon uses the typed builders).
    pub fn push(&mut self, message: MavMessage) {
        self.messages.push(message);
    }

    /// The companion's HEARTBEAT ([`encode::heartbeat`]).
    pub fn heartbeat(&mut self) {
        self.messages.push(encode::heartbeat());
    }

    /// GNSS_INTEGRITY reporting `spoofing` ([`encode::gnss_integrity`]).
    pub fn gnss_integrity(&mut self, receiver_id: u8, spoofing: SpoofingState) {
        self.messages
            .push(encode::gnss_integrity(receiver_id, spoofing));
    }

    /// COMMAND_LONG ([`encode::command_long`]).
    pub fn command_long(&mut self, target: Target, command: &Command, confirmation: u8) {
        self.messages
            .push(encode::command_long(target, command, confirmation));
    }

    /// COMMAND_ACK answering a command addressed to us, to its sender
    /// ([`encode::command_ack`]).
    pub fn command_ack(&mut self, command: &CompanionCommand, result: CommandResult) {
        self.messages.push(encode::command_ack(
            command.sender(),
            command.command_id,
            result,
        ));
    }

    /// TIMESYNC answering `request` with our time `tc1_ns`
    /// ([`encode::timesync_response`]).
    pub fn timesync_response(&mut self, request: &TimesyncRequest, tc1_ns: i64) {
        self.messages.push(encode::timesync_response(
            request.sender(),
            tc1_ns,
            request.ts1_ns,
        ));
    }

    /// The TIMESYNC messages queued, as (tc1, ts1, target system, target
    /// component), in order (for tests that must not name MAVLink types).
    #[must_use]
    pub fn timesyncs(&self) -> Vec<(i64, i64, u8, u8)> {
        self.messages
            .iter()
            .filter_map(|m| match m {
                MavMessage::TIMESYNC(t) => {
                    Some((t.tc1, t.ts1, t.target_system, t.target_component))
                }
                _ => None,
            })
            .collect()
    }

    /// The COMMAND_ACKs queued, as (command id, result, target system, target
    /// component), in order (for tests that must not name MAVLink types).
    #[must_use]
    pub fn command_acks(&self) -> Vec<(u32, CommandResult, u8, u8)> {
        self.messages
            .iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_ACK(a) => Some((
                    a.command as u32,
                    CommandResult::from_mav(a.result),
                    a.target_system,
                    a.target_component,
                )),
                _ => None,
            })
            .collect()
    }

    /// The COMMAND_LONGs queued: (command id, param1…param7), in order (for tests
    /// that must not name MAVLink types).
    #[must_use]
    pub fn command_longs(&self) -> Vec<(u32, [f32; 7])> {
        self.messages
            .iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_LONG(c) => Some((
                    c.command as u32,
                    [
                        c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                    ],
                )),
                _ => None,
            })
            .collect()
    }

    /// STATUSTEXT frames ([`encode::statustext`]).
    ///
    /// # Errors
    /// As [`encode::statustext`]; nothing is queued then.
    pub fn statustext(
        &mut self,
        severity: Severity,
        text: &str,
        id: u16,
    ) -> Result<(), EncodeError> {
        self.messages
            .extend(encode::statustext(severity, text, id)?);
        Ok(())
    }

    /// A velocity setpoint ([`encode::velocity_setpoint_ned`]).
    ///
    /// # Errors
    /// As [`encode::velocity_setpoint_ned`]; nothing is queued then.
    pub fn velocity_setpoint_ned(
        &mut self,
        target: Target,
        time_boot_ms: u32,
        velocity_ned_m_s: [f64; 3],
    ) -> Result<(), EncodeError> {
        self.messages.push(encode::velocity_setpoint_ned(
            target,
            time_boot_ms,
            velocity_ned_m_s,
        )?);
        Ok(())
    }

    /// ODOMETRY for the autopilot's ExternalNav source ([`encode::odometry`]).
    ///
    /// # Errors
    /// As [`encode::odometry`]; nothing is queued then.
    pub fn odometry(
        &mut self,
        estimate: &ExternalNavNed,
        frames: OdometryFrames,
    ) -> Result<(), EncodeError> {
        self.messages.push(encode::odometry(estimate, frames)?);
        Ok(())
    }

    /// COMMAND_INT MAV_CMD_EXTERNAL_POSITION_ESTIMATE
    /// ([`encode::external_position_estimate`]).
    ///
    /// # Errors
    /// As [`encode::external_position_estimate`]; nothing is queued then.
    pub fn external_position_estimate(
        &mut self,
        target: Target,
        time_us: u64,
        lat_deg: f64,
        lon_deg: f64,
        accuracy_m: f64,
    ) -> Result<(), EncodeError> {
        self.messages.push(encode::external_position_estimate(
            target, time_us, lat_deg, lon_deg, accuracy_m,
        )?);
        Ok(())
    }

    /// PARAM_REQUEST_READ of `name` by name ([`encode::param_request_read`]).
    ///
    /// # Errors
    /// As [`encode::param_request_read`]; nothing is queued then.
    pub fn param_request_read(&mut self, target: Target, name: &str) -> Result<(), EncodeError> {
        self.messages
            .push(encode::param_request_read(target, name)?);
        Ok(())
    }

    /// PARAM_SET of `name` ([`encode::param_set`]).
    ///
    /// # Errors
    /// As [`encode::param_set`]; nothing is queued then.
    pub fn param_set(
        &mut self,
        target: Target,
        name: &str,
        wire: f32,
        param_type: u8,
    ) -> Result<(), EncodeError> {
        self.messages
            .push(encode::param_set(target, name, wire, param_type)?);
        Ok(())
    }

    /// The PARAM_SETs queued, as (name, float field bits, param type), in order (for
    /// tests that must not name MAVLink types).
    #[must_use]
    pub fn param_sets(&self) -> Vec<(String, u32, u8)> {
        self.messages
            .iter()
            .filter_map(|m| match m {
                MavMessage::PARAM_SET(r) => Some((
                    r.param_id.to_str().unwrap_or("").to_owned(),
                    r.param_value.to_bits(),
                    r.param_type as u8,
                )),
                _ => None,
            })
            .collect()
    }

    /// The PARAM_REQUEST_READs queued, as (name, target system, target component),
    /// in order (for tests that must not name MAVLink types).
    #[must_use]
    pub fn param_requests(&self) -> Vec<(String, u8, u8)> {
        self.messages
            .iter()
            .filter_map(|m| match m {
                MavMessage::PARAM_REQUEST_READ(r) => Some((
                    r.param_id.to_str().unwrap_or("").to_owned(),
                    r.target_system,
                    r.target_component,
                )),
                _ => None,
            })
            .collect()
    }

    /// The ODOMETRYs queued, as (time µs, NED position m, frame_id, child_frame_id,
    /// reset_counter), in order (for tests that must not name MAVLink types).
    #[must_use]
    pub fn odometries(&self) -> Vec<(u64, [f32; 3], u8, u8, u8)> {
        self.messages
            .iter()
            .filter_map(|m| match m {
                MavMessage::ODOMETRY(o) => Some((
                    o.time_usec,
                    [o.x, o.y, o.z],
                    o.frame_id as u8,
                    o.child_frame_id as u8,
                    o.reset_counter,
                )),
                _ => None,
            })
            .collect()
    }

    /// NAMED_VALUE_FLOAT ([`encode::named_value_float`]).
    ///
    /// # Errors
    /// As [`encode::named_value_float`]; nothing is queued then.
    pub fn named_value_float(
        &mut self,
        time_boot_ms: u32,
        name: &str,
        value: f32,
    ) -> Result<(), EncodeError> {
        self.messages
            .push(encode::named_value_float(time_boot_ms, name, value)?);
        Ok(())
    }

    /// The NAMED_VALUE_FLOATs queued, as (name, value), in order (for tests and
    /// reports that must not name MAVLink types).
    #[must_use]
    pub fn named_values(&self) -> Vec<(String, f32)> {
        self.messages
            .iter()
            .filter_map(|m| match m {
                MavMessage::NAMED_VALUE_FLOAT(v) => Some((
                    String::from_utf8_lossy(&v.name[..])
                        .trim_end_matches('\0')
                        .to_owned(),
                    v.value,
                )),
                _ => None,
            })
            .collect()
    }

    /// The STATUSTEXTs queued (each chunk's text), in order.
    #[must_use]
    pub fn texts(&self) -> Vec<String> {
        self.messages
            .iter()
            .filter_map(|m| match m {
                MavMessage::STATUSTEXT(t) => Some(
                    String::from_utf8_lossy(&t.text[..])
                        .trim_end_matches('\0')
                        .to_owned(),
                ),
                _ => None,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refused_text_queues_nothing() {
        let mut out = Outbox::default();
        let long = "x".repeat(encode::STATUSTEXT_CHUNK_BYTES * encode::STATUSTEXT_MAX_CHUNKS + 1);
        assert!(out.statustext(Severity::Info, &long, 1).is_err());
        assert!(out.named_value_float(0, "much_too_long_name", 1.0).is_err());
        assert!(
            out.velocity_setpoint_ned(Target::autopilot(1), 0, [f64::NAN, 0.0, 0.0])
                .is_err()
        );
        assert!(out.is_empty());
    }

    #[test]
    fn builders_queue_in_order_and_drain_empties() {
        let mut out = Outbox::with_capacity(4);
        out.heartbeat();
        assert!(out.statustext(Severity::Notice, "hello", 1).is_ok());
        out.gnss_integrity(0, SpoofingState::Detected);
        assert_eq!(out.len(), 3);
        assert_eq!(out[0], encode::heartbeat());
        assert_eq!(out[2], encode::gnss_integrity(0, SpoofingState::Detected));
        assert_eq!(out.drain().count(), 3);
        assert!(out.is_empty());
    }
}
