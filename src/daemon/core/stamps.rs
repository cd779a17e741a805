//! The stamp checks: each GNSS fix's and each inertial sample's vehicle stamp checked
//! against the monitor's clock by its stream's own [`VehicleClock`] ([`super::super::clock`]),
//! mapped across a re-sync, dropped when implausible or repeated.

use super::{Brain, Core, DaemonError, Flow};
use crate::daemon::clock::{Stamp, VehicleClock};
use crate::link::frame::Outbox;
use crate::link::vocab::{GpsRaw, ImuSource, Severity, Telemetry};
use crate::monitor::decision_log::Event;
use crate::time::MonitorUs;

/// One stamp check per sample stream: each message's own clock, since each stream has
/// its own period and an autopilot may stamp them differently.
#[derive(Debug)]
pub(super) struct SampleClocks {
    pub(super) highres_imu: VehicleClock,
    pub(super) scaled_imu: VehicleClock,
    pub(super) raw_imu: VehicleClock,
    pub(super) log_imu: VehicleClock,
    pub(super) attitude: VehicleClock,
    pub(super) baro: VehicleClock,
}

impl SampleClocks {
    fn imu(&mut self, source: ImuSource) -> &mut VehicleClock {
        match source {
            ImuSource::HighresImu => &mut self.highres_imu,
            ImuSource::ScaledImu => &mut self.scaled_imu,
            ImuSource::RawImu => &mut self.raw_imu,
            ImuSource::FlightLog => &mut self.log_imu,
        }
    }
}

impl<B: Brain> Core<B> {
    /// The fix's vehicle stamp, checked against our own clock: one implausible stamp
    /// is dropped alone, a reboot re-synchronises (see [`super::clock`]).
    pub(super) fn stamp_fix(
        &mut self,
        now_us: MonitorUs,
        fix: &mut GpsRaw,
        out: &mut Outbox,
    ) -> Result<Flow, DaemonError> {
        match self.clock.check(fix.time_us, now_us) {
            Stamp::Accept(t) => fix.time_us = t,
            Stamp::Unstamped => {}
            Stamp::Repeat => {
                self.stats.repeated_stamps += 1;
                return Ok(Flow::Done);
            }
            Stamp::Reject => {
                self.stats.implausible_stamps += 1;
                tracing::debug!(
                    time_usec = fix.time_us.as_us(),
                    "GPS_RAW_INT stamp implausible: fix dropped"
                );
                return Ok(Flow::Done);
            }
            Stamp::Resync {
                mapped_us,
                from_us,
                to_us,
            } => {
                self.stats.time_resyncs += 1;
                fix.time_us = mapped_us;
                self.log.event(&Event::TimeResync {
                    t_us: mapped_us,
                    from_us,
                    to_us,
                })?;
                tracing::warn!(
                    from_us = from_us.as_us(),
                    to_us = to_us.as_us(),
                    "vehicle clock re-synchronised (autopilot reboot?)"
                );
                self.text(
                    Severity::Warning,
                    "driftguard: vehicle clock jumped, re-synchronised",
                    out,
                );
                // A reboot forgets the stream requests: ask again, now.
                self.request_streams(now_us);
                self.submit_pending(now_us, out)?;
            }
        }
        self.vehicle_us = self.vehicle_us.max(fix.time_us);
        if !fix.time_us.is_zero() {
            self.last_fix_us = Some((fix.time_us, now_us));
        }
        Ok(Flow::Continue)
    }

    /// An inertial sample's stamp, checked by its message's own clock and mapped
    /// (like the fixes': one implausible stamp dropped alone, a reboot re-synchronised);
    /// false when the sample must be dropped (implausible, a repeat, or unstamped).
    /// Other telemetry passes untouched.
    pub(super) fn sample_stamp(&mut self, now_us: MonitorUs, telemetry: &mut Telemetry) -> bool {
        let (clock, time_us) = match telemetry {
            Telemetry::Imu(i) => (self.sample_clocks.imu(i.source), &mut i.time_us),
            Telemetry::Attitude(a) => (&mut self.sample_clocks.attitude, &mut a.time_us),
            Telemetry::Baro(b) => (&mut self.sample_clocks.baro, &mut b.time_us),
            _ => return true,
        };
        match clock.check(*time_us, now_us) {
            Stamp::Accept(t) | Stamp::Resync { mapped_us: t, .. } => {
                *time_us = t;
                true
            }
            Stamp::Unstamped | Stamp::Reject | Stamp::Repeat => false,
        }
    }
}
