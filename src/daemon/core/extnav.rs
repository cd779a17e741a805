//! The ExternalNav stream: the companion's estimate onto the vehicle's link while an
//! `extnav` response step runs.
//!
//! While the brain's output carries an estimate ([`BrainOutput::extnav`], filled from
//! [`crate::monitor::Decision::extnav`]), every tick queues one ODOMETRY for the vehicle
//! ([`crate::link::encode::odometry`]: NED about the autopilot's origin, frames
//! labelled for the autopilot its HEARTBEAT names), before the tick's setpoint and named
//! values (so a lockstep SITL has it before it steps). The first tick of each stream
//! also sends MAV_CMD_EXTERNAL_POSITION_ESTIMATE (COMMAND_INT, the estimate's latitude
//! and longitude from HOME_POSITION, accuracy = the horizontal σ), once and outside the
//! command protocol's retries: its refusal (ArduPilot takes it only while
//! dead-reckoning) is logged and changes nothing. Nothing is streamed before the
//! vehicle and its home are known, while the link is lost, or in a passive replay
//! (counted in [`CoreStats::odometry_skipped`](super::CoreStats::odometry_skipped)). All
//! of it goes through the same [`Outbox`] and pinned identity as every other frame.
//!
//! A move of HOME_POSITION or GPS_GLOBAL_ORIGIN during a stream moves the estimate's
//! placement: the stream's reset counter steps, so the autopilot takes it as a reset.

#[cfg(doc)]
use super::BrainOutput;
use super::{Brain, Core};
use crate::link::frame::Outbox;
use crate::link::vocab::{
    Command, CommandAck, CommandResult, ExternalNavNed, GPS_GLOBAL_ORIGIN_ID, GlobalOrigin,
    HomePosition, OdometryFrames, north_east_m, offset_lat_lon_deg,
};
use crate::monitor::ExtNavEstimate;
use crate::monitor::watchdog::LinkState;
use crate::time::MonitorUs;

/// The ExternalNav stream's state in the core.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct ExtNavStream {
    /// Streaming now (the last tick carried an estimate).
    pub(super) active: bool,
    /// ODOMETRY.reset_counter: incremented at the start of each stream (each one
    /// starts from the companion filter's rollback, a jump the autopilot must take
    /// as a reset, not fuse as a measurement).
    pub(super) resets: u8,
    /// The one-shot MAV_CMD_EXTERNAL_POSITION_ESTIMATE of this stream is sent.
    pub(super) position_estimate_sent: bool,
    /// An ODOMETRY of this stream was refused by the encoder (an estimate outside
    /// what ODOMETRY carries, e.g. σ > 10 km after long dead reckoning) and said:
    /// later refusals of the same stream are counted and logged at debug only.
    pub(super) refusal_said: bool,
}

impl<B: Brain> Core<B> {
    /// One tick's ExternalNav estimate onto the link: ODOMETRY (NED about the origin:
    /// home's local position added), and at the first tick of a stream
    /// MAV_CMD_EXTERNAL_POSITION_ESTIMATE with the estimate's latitude and longitude
    /// (from HOME_POSITION). Only to the known vehicle, over a connected link, once
    /// its home is known; otherwise counted as skipped. Never in a passive replay.
    pub(super) fn stream_extnav(
        &mut self,
        now_us: MonitorUs,
        est: &ExtNavEstimate,
        out: &mut Outbox,
    ) {
        if self.cfg.passive {
            return;
        }
        let (Some(target), Some(home), LinkState::Connected) =
            (self.target(), self.home, self.watchdog.state())
        else {
            self.stats.odometry_skipped += 1;
            return;
        };
        let starting = !self.extnav.active;
        if starting {
            self.extnav = ExtNavStream {
                active: true,
                resets: self.extnav.resets.wrapping_add(1),
                position_estimate_sent: false,
                refusal_said: false,
            };
            tracing::info!(
                resets = self.extnav.resets,
                "ExternalNav stream started: ODOMETRY to the autopilot every tick"
            );
        }
        if starting && self.origin.is_none() && self.odometry_frames == OdometryFrames::ArduPilot {
            // ArduPilot's HOME_POSITION does not say where home is in its local frame;
            // GPS_GLOBAL_ORIGIN does (sent on the next frame's advance).
            self.pending.push_back(Command::RequestMessage {
                message_id: GPS_GLOBAL_ORIGIN_ID,
            });
        }
        let ned = ExternalNavNed::from_enu_about_home(
            est.t_us,
            est.pos_enu_m,
            est.vel_enu_m_s,
            est.pos_sigma_m,
            est.vel_sigma_m_s,
            self.home_about_origin(&home),
            self.extnav.resets,
        );
        if !self.extnav.position_estimate_sent {
            self.extnav.position_estimate_sent = true;
            let (lat, lon) = offset_lat_lon_deg(
                home.lat_deg,
                home.lon_deg,
                est.pos_enu_m[1],
                est.pos_enu_m[0],
            );
            match out.external_position_estimate(
                target,
                est.t_us,
                lat,
                lon,
                ned.horizontal_sigma_m(),
            ) {
                Ok(()) => self.stats.position_estimates_sent += 1,
                Err(e) => tracing::warn!(%e, "EXTERNAL_POSITION_ESTIMATE not sent"),
            }
        }
        match out.odometry(&ned, self.odometry_frames) {
            Ok(()) => {
                self.stats.odometry_sent += 1;
                // PX4: the base of the ODOMETRY between ticks (`upsample.rs`).
                self.upsample_base(now_us, &ned);
            }
            Err(e) => {
                self.stats.odometry_skipped += 1;
                if self.extnav.refusal_said {
                    tracing::debug!(%e, "ODOMETRY not sent");
                } else {
                    self.extnav.refusal_said = true;
                    tracing::warn!(
                        %e,
                        "ODOMETRY not sent (the estimate is outside what ODOMETRY carries); further refusals of this stream are counted (odometry_skipped in the 'ExternalNav stream' line at shutdown), not repeated"
                    );
                }
            }
        }
    }

    /// Home in the autopilot's local NED frame: from GPS_GLOBAL_ORIGIN when the
    /// autopilot sent it (north/east on the tangent plane at the origin, down = the
    /// origin's altitude minus home's), else HOME_POSITION's x, y, z.
    fn home_about_origin(&self, home: &HomePosition) -> [f64; 3] {
        match self.origin {
            Some(o) => {
                let (n, e) = north_east_m(o.lat_deg, o.lon_deg, home.lat_deg, home.lon_deg);
                [n, e, o.alt_msl_m - home.alt_msl_m]
            }
            None => home.local_ned_m,
        }
    }

    /// The answer to MAV_CMD_EXTERNAL_POSITION_ESTIMATE: logged, never escalated (a
    /// one-shot reset the ODOMETRY stream does not depend on; ArduPilot refuses it
    /// unless its EKF is dead-reckoning, PX4 may not know it).
    pub(super) fn position_estimate_ack(&mut self, ack: &CommandAck) {
        match ack.result {
            CommandResult::Accepted => {
                self.stats.position_estimates_accepted += 1;
                tracing::info!("EXTERNAL_POSITION_ESTIMATE accepted");
            }
            CommandResult::InProgress => {}
            r => tracing::info!(
                result = r.name(),
                "EXTERNAL_POSITION_ESTIMATE not accepted (the ODOMETRY stream goes on)"
            ),
        }
    }

    /// HOME_POSITION: kept as the estimate's origin; a move during a stream is a reset.
    pub(super) fn on_home(&mut self, h: &HomePosition) {
        let moved = self.home.is_some_and(|old| {
            (old.lat_deg, old.lon_deg, old.alt_msl_m, old.local_ned_m)
                != (h.lat_deg, h.lon_deg, h.alt_msl_m, h.local_ned_m)
        });
        if moved && self.extnav.active {
            self.extnav.resets = self.extnav.resets.wrapping_add(1);
        }
        self.home = Some(*h);
    }

    /// GPS_GLOBAL_ORIGIN: where ODOMETRY's NED frame is; a move during a stream is a
    /// reset.
    pub(super) fn on_origin(&mut self, o: &GlobalOrigin) {
        if self.origin != Some(*o) && self.extnav.active {
            self.extnav.resets = self.extnav.resets.wrapping_add(1);
        }
        self.origin = Some(*o);
    }

    /// After a tick: a stream whose tick carried no estimate has ended.
    pub(super) fn end_extnav_if_stopped(&mut self, streaming: bool) {
        if !streaming && self.extnav.active {
            self.extnav.active = false;
            tracing::warn!(
                sent = self.stats.odometry_sent,
                "ExternalNav stream stopped: the autopilot dead-reckons once its timeout passes"
            );
        }
    }
}
