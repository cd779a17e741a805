//! Link liveness from the autopilot's HEARTBEAT (DESIGN.md §6 "link loss: heartbeat
//! timeout → degraded state, never a fake connected"), as a pure state machine with
//! time as an argument.
//!
//! States: [`LinkState::AwaitingHeartbeat`] until the first autopilot heartbeat, then
//! [`LinkState::Connected`]; no heartbeat for `timeout_us` → [`LinkState::Lost`]; the
//! next heartbeat → `Connected` again ([`Transition::Recovered`]). Only heartbeats
//! count (feed it `Telemetry::Heartbeat`, which the decoder already restricts to the
//! autopilot of the target system): other traffic does not prove the autopilot alive.
//! A clock that steps backwards never declares the link lost early (the elapsed time
//! saturates at zero).

/// Liveness of the autopilot link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkState {
    /// No autopilot heartbeat yet.
    AwaitingHeartbeat,
    /// Heartbeats arriving.
    Connected,
    /// No heartbeat within the timeout (detectors pause, they do not reset).
    Lost,
}

/// A change of [`LinkState`] to report (log, STATUSTEXT, decision log).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transition {
    /// First heartbeat.
    Connected,
    /// Heartbeat timeout.
    Lost {
        /// Time since the last heartbeat (µs).
        silent_us: u64,
    },
    /// Heartbeat after a loss.
    Recovered {
        /// How long the link was silent (µs).
        silent_us: u64,
    },
}

/// The heartbeat watchdog.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkWatchdog {
    timeout_us: u64,
    last_heartbeat_us: Option<u64>,
    state: LinkState,
}

/// Default heartbeat timeout: 3 s (three missed 1 Hz heartbeats).
pub const DEFAULT_HEARTBEAT_TIMEOUT_US: u64 = 3_000_000;

impl LinkWatchdog {
    /// A watchdog declaring the link lost after `timeout_us` without a heartbeat.
    #[must_use]
    pub fn new(timeout_us: u64) -> Self {
        Self {
            timeout_us,
            last_heartbeat_us: None,
            state: LinkState::AwaitingHeartbeat,
        }
    }

    /// Current state.
    #[must_use]
    pub fn state(&self) -> LinkState {
        self.state
    }

    /// An autopilot heartbeat arrived at `now_us`.
    pub fn on_heartbeat(&mut self, now_us: u64) -> Option<Transition> {
        let previous = self.last_heartbeat_us.replace(now_us);
        let transition = match self.state {
            LinkState::AwaitingHeartbeat => Some(Transition::Connected),
            LinkState::Lost => Some(Transition::Recovered {
                silent_us: previous.map_or(0, |p| now_us.saturating_sub(p)),
            }),
            LinkState::Connected => None,
        };
        self.state = LinkState::Connected;
        transition
    }

    /// Advance to `now_us` (call on every tick and every receive timeout).
    pub fn poll(&mut self, now_us: u64) -> Option<Transition> {
        let last = self.last_heartbeat_us?;
        let silent_us = now_us.saturating_sub(last);
        if self.state == LinkState::Connected && silent_us >= self.timeout_us {
            self.state = LinkState::Lost;
            return Some(Transition::Lost { silent_us });
        }
        None
    }
}

impl Default for LinkWatchdog {
    fn default() -> Self {
        Self::new(DEFAULT_HEARTBEAT_TIMEOUT_US)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn connects_loses_and_recovers_on_a_manual_clock() {
        let mut w = LinkWatchdog::new(3_000);
        assert_eq!(
            w.poll(10_000),
            None,
            "never lost before the first heartbeat"
        );
        assert_eq!(w.state(), LinkState::AwaitingHeartbeat);
        assert_eq!(w.on_heartbeat(10_000), Some(Transition::Connected));
        assert_eq!(w.on_heartbeat(11_000), None);
        assert_eq!(w.poll(13_999), None);
        assert_eq!(w.poll(14_000), Some(Transition::Lost { silent_us: 3_000 }));
        assert_eq!(w.state(), LinkState::Lost);
        assert_eq!(w.poll(20_000), None, "reported once");
        assert_eq!(
            w.on_heartbeat(21_000),
            Some(Transition::Recovered { silent_us: 10_000 })
        );
        assert_eq!(w.state(), LinkState::Connected);
    }

    #[test]
    fn a_clock_stepping_back_does_not_lose_the_link() {
        let mut w = LinkWatchdog::new(3_000);
        w.on_heartbeat(10_000);
        assert_eq!(w.poll(5_000), None);
        assert_eq!(w.state(), LinkState::Connected);
    }
}
