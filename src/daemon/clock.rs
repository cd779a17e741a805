//! The vehicle's clock as the daemon trusts it: one implausible GPS_RAW_INT stamp
//! (0 from a stranger, 2⁶⁴−1, a jump of hours) is rejected alone and never becomes
//! the reference, and an autopilot reboot (its boot time going back) is detected and
//! re-synchronised so that the tick's time runs on, continuous, with the detectors'
//! state kept.
//!
//! The monitor orders everything on its own monotonic clock (`now_us`, the shell's
//! or the recording's); the autopilot's stamps are only checked against it. A stamp
//! is *plausible* when it advances on the last accepted one by more than 0 and by at
//! most `max(elapsed, interval) · SLACK + TOLERANCE_US`, where `elapsed` is the
//! monitor's time since that fix and `interval` the stream's nominal period: real
//! time (vehicle ≈ monitor clock, with link jitter), a lockstep rehearsal (the vehicle
//! runs far faster than the wall clock, one interval per fix) and an outage (both
//! advance by the outage) all pass, a stamp from hours away does not.
//!
//! Re-sync: [`RESYNC_AFTER`] consecutive implausible stamps that are plausible *with
//! each other* (each advancing on the previous one as above) mean the autopilot's
//! clock really moved (a reboot resets boot time; a GNSS-time source may step): the
//! clock adopts them and reports [`Stamp::Resync`], and from then on maps the
//! vehicle's stamps by an offset so that the mapped time continues one interval after
//! the last accepted fix. A zero stamp ("unknown") is passed through only while no
//! stamp was ever seen (logs whose autopilot never stamps its fixes tick on the
//! record time); once a reference exists it is rejected like any other implausible
//! stamp.

/// No clock an autopilot stamps its fixes with (µs since boot, or since the UNIX
/// epoch: ≈ 1.8·10¹⁵ in 2026) comes near this (2⁶², ≈ 146,000 years): a stamp at or
/// above it is rejected always, even as the first one seen, so 2⁶⁴−1 can never become
/// the reference a later good fix is measured against.
pub const MAX_STAMP_US: u64 = 1 << 62;
/// How many consecutive, mutually consistent, implausible stamps re-synchronise.
pub const RESYNC_AFTER: u32 = 3;
/// Slack factor on the allowed advance.
pub const SLACK: u64 = 2;
/// Allowed advance beyond `SLACK · max(elapsed, interval)`, µs (link jitter,
/// buffering in a radio or a router).
pub const TOLERANCE_US: u64 = 2_000_000;

use crate::time::{MonitorUs, VehicleUs};

/// What the clock made of one stamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stamp {
    /// Plausible: tick at this (mapped) vehicle time.
    Accept(VehicleUs),
    /// The autopilot never stamps its fixes: tick on the monitor's time.
    Unstamped,
    /// Implausible: this fix is not ticked; the reference is unchanged.
    Reject,
    /// The same stamp as the last accepted fix: a repeat (receivers resend their
    /// last fix, e.g. while they have none), not a new fix; not ticked.
    Repeat,
    /// The vehicle's clock moved for good (reboot or step): tick at `mapped_us`;
    /// the raw stamps went from `from_us` to `to_us`.
    Resync {
        /// Mapped tick time (continues the previous ones).
        mapped_us: VehicleUs,
        /// The last accepted raw stamp before the move.
        from_us: VehicleUs,
        /// The raw stamp that completed the re-sync.
        to_us: VehicleUs,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Seen {
    raw: VehicleUs,
    now: MonitorUs,
}

/// The plausibility check and mapping of one stream's stamps (see the module doc).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VehicleClock {
    interval_us: u64,
    last: Option<Seen>,
    /// mapped = raw + offset, µs (wrapping arithmetic on u64: offsets may be negative).
    offset_us: u64,
    last_mapped: VehicleUs,
    candidate: Option<(Seen, u32)>,
}

impl VehicleClock {
    /// A clock for a stream with nominal period `interval_us` (> 0).
    #[must_use]
    pub fn new(interval_us: u64) -> Self {
        Self {
            interval_us: interval_us.max(1),
            last: None,
            offset_us: 0,
            last_mapped: VehicleUs::ZERO,
            candidate: None,
        }
    }

    fn plausible(&self, prev: Seen, raw: VehicleUs, now: MonitorUs) -> bool {
        let elapsed = now.saturating_sub(prev.now);
        let max_step = elapsed
            .max(self.interval_us)
            .saturating_mul(SLACK)
            .saturating_add(TOLERANCE_US);
        raw > prev.raw && raw.saturating_sub(prev.raw) <= max_step
    }

    /// `raw` moved by the re-sync offset.
    fn mapped(&self, raw: VehicleUs) -> VehicleUs {
        VehicleUs::from_us(raw.as_us().wrapping_add(self.offset_us))
    }

    /// Check the stamp `raw` of a fix received at the monitor's `now`.
    pub fn check(&mut self, raw: VehicleUs, now: MonitorUs) -> Stamp {
        if raw.as_us() >= MAX_STAMP_US {
            return Stamp::Reject;
        }
        let Some(prev) = self.last else {
            if raw.is_zero() {
                return Stamp::Unstamped;
            }
            self.last = Some(Seen { raw, now });
            self.last_mapped = raw;
            return Stamp::Accept(raw);
        };
        if raw == prev.raw {
            return Stamp::Repeat;
        }
        if !raw.is_zero() && self.plausible(prev, raw, now) {
            self.candidate = None;
            self.last = Some(Seen { raw, now });
            self.last_mapped = self.mapped(raw);
            return Stamp::Accept(self.last_mapped);
        }
        if raw.is_zero() {
            return Stamp::Reject;
        }
        let seen = Seen { raw, now };
        let count = match self.candidate {
            Some((c, n)) if self.plausible(c, raw, now) => n + 1,
            _ => 1,
        };
        if count < RESYNC_AFTER {
            self.candidate = Some((seen, count));
            return Stamp::Reject;
        }
        // Adopt: the mapped time continues one interval after the last accepted fix.
        let mapped = self.last_mapped.saturating_add(self.interval_us);
        self.offset_us = mapped.as_us().wrapping_sub(raw.as_us());
        self.candidate = None;
        self.last = Some(seen);
        self.last_mapped = mapped;
        Stamp::Resync {
            mapped_us: mapped,
            from_us: prev.raw,
            to_us: raw,
        }
    }

    /// Forget everything (a new vehicle).
    pub fn reset(&mut self) {
        *self = Self::new(self.interval_us);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: u64 = 200_000;

    fn v(us: u64) -> VehicleUs {
        VehicleUs::from_us(us)
    }

    fn m(us: u64) -> MonitorUs {
        MonitorUs::from_us(us)
    }

    #[test]
    fn a_first_stamp_of_two_to_the_sixty_four_is_rejected_and_never_the_reference() {
        let mut c = VehicleClock::new(200_000);
        assert_eq!(c.check(v(u64::MAX), m(0)), Stamp::Reject);
        assert_eq!(c.check(v(MAX_STAMP_US), m(1)), Stamp::Reject);
        assert_eq!(c.check(v(1_000_000), m(2)), Stamp::Accept(v(1_000_000)));
        assert_eq!(
            c.check(v(1_200_000), m(200_002)),
            Stamp::Accept(v(1_200_000))
        );
        assert_eq!(c.check(v(u64::MAX), m(200_003)), Stamp::Reject);
        assert_eq!(
            c.check(v(1_400_000), m(400_002)),
            Stamp::Accept(v(1_400_000))
        );
    }

    #[test]
    fn real_time_lockstep_and_outages_are_plausible() {
        let mut c = VehicleClock::new(DT);
        // Real time: vehicle and monitor advance together.
        for i in 0..10 {
            assert_eq!(
                c.check(v(1_000_000 + i * DT), m(5_000_000 + i * DT)),
                Stamp::Accept(v(1_000_000 + i * DT))
            );
        }
        // Lockstep: the vehicle runs 1000x faster than the monitor's clock.
        let mut c = VehicleClock::new(DT);
        for i in 0..10 {
            assert!(matches!(
                c.check(v(1_000_000 + i * DT), m(7 + i * 200)),
                Stamp::Accept(_)
            ));
        }
        // An outage of 30 s: both clocks advance by it.
        let mut c = VehicleClock::new(DT);
        assert!(matches!(c.check(v(1_000_000), m(0)), Stamp::Accept(_)));
        assert!(matches!(
            c.check(v(31_000_000), m(30_000_000)),
            Stamp::Accept(_)
        ));
    }

    #[test]
    fn one_bad_stamp_is_rejected_alone() {
        for bad in [0, u64::MAX, 1_000_000 + 3_600_000_000, 500_000] {
            let mut c = VehicleClock::new(DT);
            assert!(matches!(c.check(v(1_000_000), m(0)), Stamp::Accept(_)));
            assert_eq!(c.check(v(bad), m(DT)), Stamp::Reject, "{bad}");
            // The next good fix is accepted: the bad stamp never became the reference.
            assert_eq!(
                c.check(v(1_000_000 + 2 * DT), m(2 * DT)),
                Stamp::Accept(v(1_000_000 + 2 * DT))
            );
        }
    }

    #[test]
    fn a_reboot_resyncs_and_the_mapped_time_runs_on() {
        let mut c = VehicleClock::new(DT);
        let mut now = 0;
        let mut last = 0;
        for i in 0..50 {
            now = i * DT;
            if let Stamp::Accept(t) = c.check(v(100_000_000 + i * DT), m(now)) {
                last = t.as_us();
            }
        }
        // Reboot: boot time starts again near 1 s.
        let mut mapped = Vec::new();
        for k in 0..5 {
            now += DT;
            match c.check(v(1_000_000 + k * DT), m(now)) {
                Stamp::Reject => mapped.push(None),
                Stamp::Resync {
                    mapped_us,
                    from_us,
                    to_us,
                } => {
                    assert_eq!(from_us, v(100_000_000 + 49 * DT));
                    assert_eq!(to_us, v(1_000_000 + 2 * DT));
                    mapped.push(Some(mapped_us.as_us()));
                }
                Stamp::Accept(t) => mapped.push(Some(t.as_us())),
                Stamp::Unstamped | Stamp::Repeat => unreachable!(),
            }
        }
        assert_eq!(mapped[..2], [None, None], "two rejected before the re-sync");
        assert_eq!(mapped[2], Some(last + DT), "continues one interval on");
        assert_eq!(mapped[3], Some(last + 2 * DT));
        assert_eq!(mapped[4], Some(last + 3 * DT));
    }

    #[test]
    fn stray_bad_stamps_never_resync() {
        let mut c = VehicleClock::new(DT);
        let mut now = 0;
        for i in 0..30u64 {
            now = i * DT;
            let raw = 1_000_000 + i * DT;
            // Every third fix a stranger's stamp that is not consistent with the last one.
            let stamp = if i % 3 == 2 {
                [0, u64::MAX, 7][(i as usize / 3) % 3]
            } else {
                raw
            };
            let r = c.check(v(stamp), m(now));
            if stamp == raw {
                assert_eq!(r, Stamp::Accept(v(raw)), "fix {i}");
            } else {
                assert_eq!(r, Stamp::Reject, "fix {i}");
            }
        }
        let _ = now;
    }

    #[test]
    fn a_repeated_stamp_is_a_repeat() {
        let mut c = VehicleClock::new(DT);
        assert!(matches!(c.check(v(1_000_000), m(0)), Stamp::Accept(_)));
        assert_eq!(c.check(v(1_000_000), m(DT)), Stamp::Repeat);
        assert_eq!(
            c.check(v(1_000_000 + DT), m(2 * DT)),
            Stamp::Accept(v(1_000_000 + DT))
        );
    }

    #[test]
    fn unstamped_streams_tick_on_the_monitors_time() {
        let mut c = VehicleClock::new(DT);
        assert_eq!(c.check(v(0), m(5)), Stamp::Unstamped);
        assert_eq!(c.check(v(0), m(6)), Stamp::Unstamped);
    }
}
