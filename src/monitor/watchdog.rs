//! The heartbeat watchdog: is the autopilot still there?
//!
//! Pure (time is an argument, `now`, on the monitor's clock: [`MonitorUs`]). The autopilot's HEARTBEAT is the vehicle's
//! liveness (the link layer passes on only the target autopilot's heartbeats: cameras,
//! gimbals and our own frames never count, so there is no fake liveness). States:
//!
//! - [`LinkState::Waiting`]: no heartbeat yet;
//! - [`LinkState::Connected`]: the last heartbeat is younger than the timeout;
//! - [`LinkState::Lost`]: no heartbeat for the timeout. The monitor then pauses its
//!   detectors (they are not reset: the attack may still be under way when the link
//!   comes back) and reports GNSS_INTEGRITY as unknown.
//!
//! Recovery is the next heartbeat. Invariant: a state change is reported exactly once
//! ([`Transition`]), and a heartbeat whose time is earlier than the previous one is
//! taken as "now" for liveness (it proves the peer is there) without moving the
//! reference backwards.

use crate::time::MonitorUs;

/// Liveness of the autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkState {
    /// No heartbeat heard yet.
    Waiting,
    /// Heartbeats arriving.
    Connected,
    /// No heartbeat for the timeout.
    Lost,
}

impl LinkState {
    /// `waiting` / `connected` / `lost`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Waiting => "waiting",
            Self::Connected => "connected",
            Self::Lost => "lost",
        }
    }
}

/// A state change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transition {
    /// The first heartbeat.
    Connected,
    /// Heartbeats stopped; `silent_us` since the last one.
    Lost {
        /// Time since the last heartbeat (µs).
        silent_us: u64,
    },
    /// A heartbeat after a loss; `outage_us` since the last one before the loss.
    Recovered {
        /// Gap between the two heartbeats (µs).
        outage_us: u64,
    },
}

/// The watchdog.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Watchdog {
    timeout_us: u64,
    last_heartbeat: Option<MonitorUs>,
    state: LinkState,
    losses: u64,
}

impl Watchdog {
    /// A watchdog declaring the link lost after `timeout_us` without a heartbeat.
    #[must_use]
    pub fn new(timeout_us: u64) -> Self {
        Self {
            timeout_us: timeout_us.max(1),
            last_heartbeat: None,
            state: LinkState::Waiting,
            losses: 0,
        }
    }

    /// Current state.
    #[must_use]
    pub fn state(&self) -> LinkState {
        self.state
    }

    /// Times the link was lost.
    #[must_use]
    pub fn losses(&self) -> u64 {
        self.losses
    }

    /// The autopilot's heartbeat arrived at `now`.
    pub fn on_heartbeat(&mut self, now: MonitorUs) -> Option<Transition> {
        let previous = self.last_heartbeat;
        let now = previous.map_or(now, |p| now.max(p));
        self.last_heartbeat = Some(now);
        match self.state {
            LinkState::Waiting => {
                self.state = LinkState::Connected;
                Some(Transition::Connected)
            }
            LinkState::Lost => {
                self.state = LinkState::Connected;
                Some(Transition::Recovered {
                    outage_us: previous.map_or(0, |p| now.saturating_sub(p)),
                })
            }
            LinkState::Connected => None,
        }
    }

    /// Advance to `now`: reports the loss once when the timeout has passed.
    pub fn poll(&mut self, now: MonitorUs) -> Option<Transition> {
        let last = self.last_heartbeat?;
        let silent_us = now.saturating_sub(last);
        if self.state == LinkState::Connected && silent_us >= self.timeout_us {
            self.state = LinkState::Lost;
            self.losses += 1;
            return Some(Transition::Lost { silent_us });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(us: u64) -> MonitorUs {
        MonitorUs::from_us(us)
    }

    #[test]
    fn connects_loses_once_and_recovers() {
        let mut w = Watchdog::new(3_000_000);
        assert_eq!(
            w.poll(m(10_000_000)),
            None,
            "no loss before the first heartbeat"
        );
        assert_eq!(w.state(), LinkState::Waiting);
        assert_eq!(w.on_heartbeat(m(1_000_000)), Some(Transition::Connected));
        assert_eq!(w.on_heartbeat(m(2_000_000)), None);
        assert_eq!(w.poll(m(4_999_999)), None);
        assert_eq!(
            w.poll(m(5_000_000)),
            Some(Transition::Lost {
                silent_us: 3_000_000
            })
        );
        assert_eq!(w.poll(m(9_000_000)), None, "reported once");
        assert_eq!(w.state(), LinkState::Lost);
        assert_eq!(
            w.on_heartbeat(m(12_000_000)),
            Some(Transition::Recovered {
                outage_us: 10_000_000
            })
        );
        assert_eq!(w.state(), LinkState::Connected);
        assert_eq!(w.losses(), 1);
    }

    #[test]
    fn time_going_backwards_does_not_rewind_the_reference() {
        let mut w = Watchdog::new(1_000);
        w.on_heartbeat(m(10_000));
        assert_eq!(w.on_heartbeat(m(5_000)), None);
        assert_eq!(w.poll(m(10_999)), None);
        assert!(matches!(w.poll(m(11_000)), Some(Transition::Lost { .. })));
    }
}
