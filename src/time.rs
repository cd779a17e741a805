//! Time in driftguard, one type per base, so that a time of one base passed where
//! another is meant does not compile.
//!
//! | base | type | what it counts | where it comes from |
//! | --- | --- | --- | --- |
//! | the monitor's clock | [`MonitorUs`] | µs on the monitor's own monotonic clock | the shell's `Instant` (live), a recording's record time (replay), a log's timeline (flight logs) |
//! | the vehicle's clock | [`VehicleUs`] | µs since the autopilot's boot | MAVLink stamps (`time_usec`, `time_boot_ms` · 1000), mapped by [`crate::daemon::clock::VehicleClock`] across a reboot |
//! | the tick | a tick number (`u64`), and the tick's time as a [`VehicleUs`] | decisions, one per GNSS fix (0.2 s at 5 Hz) | the fix's vehicle stamp |
//!
//! The monitor orders everything on [`MonitorUs`]: watchdog, command protocol, stream
//! requests, the readiness probe. The vehicle's stamps are checked against it, never
//! trusted to order it. The tick and everything it remembers (detectors, the
//! inertial check, the rollback's change point, the decision log's `t_us`) run on
//! the vehicle's clock, so that a lockstep rehearsal logs the same bytes for the same
//! seed however fast the machine is.
//!
//! The tick is not a third time type: its time *is* the fix's [`VehicleUs`], and its
//! number is a count, never a time (a `u64` where every time is typed cannot be
//! passed as one). The one place where the monitor's clock stands in for the
//! vehicle's is explicit and named: [`VehicleUs::standing_in_for`], for an autopilot
//! that never stamps its fixes (the tick then runs on the record time).
//!
//! Where each base lives: [`MonitorUs`] in the [`crate::daemon::core::Brain`] trait,
//! the core's entry points and every step they take, the heartbeat watchdog, the
//! command protocol, the stream requests and the replay's record time;
//! [`VehicleUs`] in the vocabulary's stamps (`GpsRaw`, `HomePosition`, `ImuRecord`,
//! `AttitudeRecord`, `BaroRecord`: `time_us`), the stamp check and its re-sync
//! mapping, the tick's time and the decision log's events, the pure tick's entry
//! points ([`crate::monitor::Monitor::tick`], `first_alarm_us`, `restore_latched`)
//! and the persisted alarm. Wire fields kept as
//! sent and never ordered by (GLOBAL_POSITION_INT's `time_boot_ms`) and a
//! recording's stored record times (`Record::time_us`, `TimedTelemetry::time_us`:
//! what a source says, before the replay makes it the monitor's clock) stay `u64`.
//!
//! Inside the pure tick ([`crate::monitor`]) and the companion's filter
//! ([`crate::nav`]) times are `u64` µs on the tick's one base: everything there
//! comes in through `Monitor::tick(VehicleUs, …)` or the IMU pairing that maps the
//! samples onto the tick's time ([`crate::daemon::inertial`]), so there is no second
//! base to confuse them with, and the detectors, the ring buffer and the rollback keep
//! their arithmetic as it is.
//!
//! Durations are `u64` µs (`_us` names): they have no base. Arithmetic is by named
//! methods only (no `Deref`, no operators): [`MonitorUs::saturating_sub`] gives the
//! µs from an earlier time of the same base, [`MonitorUs::saturating_add`] adds a
//! duration, [`MonitorUs::as_us`] leaves the type (for the wire, a format string,
//! or a computation that is about µs and not about a base).
//!
//! A vehicle stamp where the monitor's time is meant is refused:
//!
//! ```compile_fail
//! use driftguard::time::{MonitorUs, VehicleUs};
//! fn heartbeat_due(now: MonitorUs) -> bool { now.as_us() > 1_000_000 }
//! let stamp = VehicleUs::from_us(21_600_000); // GPS_RAW_INT.time_usec
//! heartbeat_due(stamp); // error[E0308]: mismatched types
//! ```
//!
//! and so is the other way round, or a bare number:
//!
//! ```compile_fail
//! use driftguard::time::{MonitorUs, VehicleUs};
//! fn tick_at(t: VehicleUs) -> u64 { t.as_us() }
//! tick_at(MonitorUs::from_us(5));
//! ```
//!
//! ```compile_fail
//! use driftguard::time::VehicleUs;
//! fn tick_at(t: VehicleUs) -> u64 { t.as_us() }
//! tick_at(5_u64);
//! ```
//!
//! while the explicit conversions compile:
//!
//! ```
//! use driftguard::time::{MonitorUs, VehicleUs};
//! let now = MonitorUs::from_us(3_000_000);
//! let t = VehicleUs::standing_in_for(now);
//! assert_eq!(t.saturating_sub(VehicleUs::from_us(1_000_000)), 2_000_000);
//! assert_eq!(now.saturating_add(500_000).as_secs_f64(), 3.5);
//! ```

/// One time base: a `u64` of µs with the same named arithmetic for each, serialised
/// as the bare number (the decision log's bytes do not depend on the type).
macro_rules! time_base {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(
            Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash,
            serde::Serialize, serde::Deserialize,
        )]
        #[serde(transparent)]
        pub struct $name(u64);

        impl $name {
            /// Time 0 of the base.
            pub const ZERO: Self = Self(0);
            /// The largest time (saturated).
            pub const MAX: Self = Self(u64::MAX);

            /// The time `us` µs into the base.
            #[must_use]
            pub const fn from_us(us: u64) -> Self {
                Self(us)
            }

            /// The time `ms` ms into the base (saturating).
            #[must_use]
            pub const fn from_ms(ms: u64) -> Self {
                Self(ms.saturating_mul(1_000))
            }

            /// The µs into the base.
            #[must_use]
            pub const fn as_us(self) -> u64 {
                self.0
            }

            /// The seconds into the base.
            #[must_use]
            pub fn as_secs_f64(self) -> f64 {
                self.0 as f64 * 1e-6
            }

            /// The µs from `earlier` to `self` (0 when `earlier` is later).
            #[must_use]
            pub const fn saturating_sub(self, earlier: Self) -> u64 {
                self.0.saturating_sub(earlier.0)
            }

            /// The µs from `earlier` to `self`, or `None` when `earlier` is later.
            #[must_use]
            pub const fn checked_sub(self, earlier: Self) -> Option<u64> {
                self.0.checked_sub(earlier.0)
            }

            /// `duration_us` later (saturating).
            #[must_use]
            pub const fn saturating_add(self, duration_us: u64) -> Self {
                Self(self.0.saturating_add(duration_us))
            }

            /// `duration_us` earlier (saturating at 0).
            #[must_use]
            pub const fn saturating_sub_us(self, duration_us: u64) -> Self {
                Self(self.0.saturating_sub(duration_us))
            }

            /// Whether this is time 0 of the base (a MAVLink stamp of 0 means "unknown").
            #[must_use]
            pub const fn is_zero(self) -> bool {
                self.0 == 0
            }
        }

        impl std::fmt::Display for $name {
            /// The µs, as the bare number the logs print.
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                self.0.fmt(f)
            }
        }
    };
}

time_base!(
    /// A time on the monitor's own monotonic clock, µs: the live shell's `Instant`
    /// since start, a recording's record time in a replay, a flight log's timeline.
    /// Everything the monitor orders (watchdog, command protocol, stream requests)
    /// runs on it.
    MonitorUs
);

time_base!(
    /// A time on the vehicle's clock, µs since the autopilot's boot: the stamps in
    /// its MAVLink messages (`time_usec`, `time_boot_ms` · 1000), after
    /// [`crate::daemon::clock::VehicleClock`] has checked and mapped them, and the
    /// time of the tick and of every decision-log `t_us`.
    VehicleUs
);

impl MonitorUs {
    /// Quantised to the tlog's resolution (the low 2 bits of a record time carry a
    /// link id), so that a live core and its replay see the same times.
    #[must_use]
    pub const fn quantised(self) -> Self {
        Self(self.0 & !3)
    }
}

impl VehicleUs {
    /// The monitor's time standing in for the vehicle's: the tick of an autopilot
    /// that never stamps its fixes runs on the record time. The one conversion
    /// between the bases.
    #[must_use]
    pub const fn standing_in_for(now: MonitorUs) -> Self {
        Self(now.0)
    }

    /// MAVLink's `time_boot_ms` of this time (saturated to `u32::MAX`).
    #[must_use]
    pub fn as_boot_ms(self) -> u32 {
        u32::try_from(self.0 / 1_000).unwrap_or(u32::MAX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arithmetic_stays_in_its_base_and_saturates() {
        let a = MonitorUs::from_us(5);
        assert_eq!(MonitorUs::from_us(3).saturating_sub(a), 0);
        assert_eq!(a.checked_sub(MonitorUs::from_us(6)), None);
        assert_eq!(MonitorUs::MAX.saturating_add(1), MonitorUs::MAX);
        assert_eq!(a.saturating_sub_us(9), MonitorUs::ZERO);
        assert_eq!(MonitorUs::from_us(7).quantised(), MonitorUs::from_us(4));
        assert_eq!(VehicleUs::from_ms(21_600).as_us(), 21_600_000);
        assert_eq!(VehicleUs::from_us(u64::MAX).as_boot_ms(), u32::MAX);
    }

    #[test]
    fn serialises_as_the_bare_number() {
        let s = serde_json::to_string(&VehicleUs::from_us(21_600_000)).unwrap_or_default();
        assert_eq!(s, "21600000");
        assert_eq!(format!("{}", MonitorUs::from_us(42)), "42");
    }
}
