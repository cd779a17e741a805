//! The MAVLink command protocol (<https://mavlink.io/en/services/command.html>) as a
//! pure state machine: time is an argument (`now_us`), nothing here sleeps or reads a
//! clock, so tests drive it with a manual clock.
//!
//! Protocol: [`CommandTracker::submit`] returns the first transmission (confirmation
//! 0). If no COMMAND_ACK arrives within `ack_timeout_us`, [`CommandTracker::poll`]
//! asks for a resend with `confirmation` incremented, up to `max_attempts`
//! transmissions in total, then reports [`Outcome::TimedOut`]. A MAV_RESULT_IN_PROGRESS
//! ack stops the resends and extends the wait to `in_progress_timeout_us` after the
//! FIRST such ack — later IN_PROGRESS acks do not extend it further, so a stream of
//! them (a stranger's, or a stuck autopilot's) cannot hold a command forever.
//! [`CommandTracker::resume`] after a link outage re-sends every command in flight at
//! once with a fresh set of attempts (the daemon does not poll the tracker while the
//! link is lost, so no command times out in an outage). The final ack maps to [`Outcome`]; anything but
//! [`Outcome::Accepted`] asks for escalation ([`Outcome::needs_escalation`]).
//!
//! Invariants: no two commands with the same MAV_CMD id are in flight at once
//! (submitting one is [`CommandError::AlreadyInFlight`]); the number in flight is
//! bounded by [`MAX_IN_FLIGHT`]; an ack matches only the in-flight command with its
//! id, from the target system and component (the autopilot the command was sent to),
//! addressed to us (or to nobody: MAVLink 1 acks carry no target).

use thiserror::Error;

use super::vocab::{Command, CommandAck, CommandResult, Identity, Outcome, Target};
use crate::time::MonitorUs;

/// At most this many different commands in flight.
pub const MAX_IN_FLIGHT: usize = 8;

/// Timing and retry bounds of the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandConfig {
    /// Wait for an ack after each transmission (µs).
    pub ack_timeout_us: u64,
    /// Transmissions in total, the first included (≥ 1).
    pub max_attempts: u8,
    /// Wait for the final ack after MAV_RESULT_IN_PROGRESS (µs).
    pub in_progress_timeout_us: u64,
}

impl Default for CommandConfig {
    /// 1 s per attempt, 8 attempts, 10 s after IN_PROGRESS (MAVLink guidance: a GCS
    /// resends with a timeout of about a second; 8 attempts rather than a GCS's few
    /// because the command is a failsafe on a possibly lossy link, see
    /// `config::DEFAULT_MAX_ATTEMPTS`).
    fn default() -> Self {
        Self {
            ack_timeout_us: 1_000_000,
            max_attempts: 8,
            in_progress_timeout_us: 10_000_000,
        }
    }
}

/// Why a command could not be submitted.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CommandError {
    /// The same MAV_CMD is already waiting for its ack.
    #[error("command {command_id} is already in flight")]
    AlreadyInFlight {
        /// MAV_CMD id.
        command_id: u32,
    },
    /// Too many different commands in flight.
    #[error("{max} commands already in flight")]
    TooManyInFlight {
        /// The bound.
        max: usize,
    },
}

/// A transmission to make now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transmit {
    /// The command.
    pub command: Command,
    /// Its addressee.
    pub target: Target,
    /// COMMAND_LONG.confirmation: 0 first, then 1, 2, …
    pub confirmation: u8,
}

/// A finished command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Completion {
    /// The command.
    pub command: Command,
    /// How it ended.
    pub outcome: Outcome,
    /// The final MAV_RESULT, if an ack came.
    pub result: Option<CommandResult>,
    /// Transmissions made.
    pub attempts: u8,
    /// First transmission (the monitor's clock).
    pub first_sent_us: MonitorUs,
    /// When it ended (the monitor's clock).
    pub completed_us: MonitorUs,
}

/// What [`CommandTracker::poll`] asks the caller to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// Send this COMMAND_LONG now.
    Transmit(Transmit),
    /// This command is finished (escalate unless accepted).
    Completed(Completion),
}

#[derive(Debug, Clone, Copy)]
struct InFlight {
    command: Command,
    target: Target,
    attempts: u8,
    first_sent_us: MonitorUs,
    deadline_us: MonitorUs,
    in_progress: bool,
    /// When the first IN_PROGRESS ack came (its wait is not extended by later ones).
    in_progress_since_us: Option<MonitorUs>,
    /// Transmissions allowed so far (`max_attempts`, plus `max_attempts` per resume).
    budget: u8,
}

/// The command protocol state for one link.
#[derive(Debug, Clone)]
pub struct CommandTracker {
    config: CommandConfig,
    us: Identity,
    in_flight: Vec<InFlight>,
}

impl CommandTracker {
    /// A tracker for commands sent as `us`.
    #[must_use]
    pub fn new(us: Identity, config: CommandConfig) -> Self {
        Self {
            config: CommandConfig {
                max_attempts: config.max_attempts.max(1),
                ..config
            },
            us,
            in_flight: Vec::with_capacity(MAX_IN_FLIGHT),
        }
    }

    /// The configuration in use.
    #[must_use]
    pub fn config(&self) -> CommandConfig {
        self.config
    }

    /// Whether a command with this MAV_CMD id is waiting for its ack.
    #[must_use]
    pub fn is_in_flight(&self, command_id: u32) -> bool {
        self.in_flight
            .iter()
            .any(|f| f.command.command_id() == command_id)
    }

    /// Commands waiting for their ack.
    #[must_use]
    pub fn in_flight_count(&self) -> usize {
        self.in_flight.len()
    }

    /// Start `command` to `target` at `now_us`: returns the first transmission.
    ///
    /// # Errors
    /// [`CommandError::AlreadyInFlight`] if the same MAV_CMD is waiting for its ack;
    /// [`CommandError::TooManyInFlight`] beyond [`MAX_IN_FLIGHT`].
    pub fn submit(
        &mut self,
        now_us: MonitorUs,
        target: Target,
        command: Command,
    ) -> Result<Transmit, CommandError> {
        let command_id = command.command_id();
        if self.is_in_flight(command_id) {
            return Err(CommandError::AlreadyInFlight { command_id });
        }
        if self.in_flight.len() >= MAX_IN_FLIGHT {
            return Err(CommandError::TooManyInFlight { max: MAX_IN_FLIGHT });
        }
        self.in_flight.push(InFlight {
            command,
            target,
            attempts: 1,
            first_sent_us: now_us,
            deadline_us: now_us.saturating_add(self.config.ack_timeout_us),
            in_progress: false,
            in_progress_since_us: None,
            budget: self.config.max_attempts,
        });
        Ok(Transmit {
            command,
            target,
            confirmation: 0,
        })
    }

    /// Feed a received COMMAND_ACK. Returns the completion if it finished a command;
    /// `None` for IN_PROGRESS acks and acks that match nothing in flight.
    pub fn on_ack(&mut self, now_us: MonitorUs, ack: &CommandAck) -> Option<Completion> {
        let addressed_to_us = (ack.target_system == 0 && ack.target_component == 0)
            || (ack.target_system == self.us.system_id
                && (ack.target_component == 0 || ack.target_component == self.us.component_id));
        if !addressed_to_us {
            return None;
        }
        let index = self.in_flight.iter().position(|f| {
            f.command.command_id() == ack.command_id
                && f.target.system_id == ack.system_id
                && (f.target.component_id == 0 || f.target.component_id == ack.component_id)
        })?;
        let Some(outcome) = Outcome::from_result(ack.result) else {
            let f = &mut self.in_flight[index];
            f.in_progress = true;
            let since = *f.in_progress_since_us.get_or_insert(now_us);
            f.deadline_us = since.saturating_add(self.config.in_progress_timeout_us);
            return None;
        };
        let f = self.in_flight.remove(index);
        Some(Completion {
            command: f.command,
            outcome,
            result: Some(ack.result),
            attempts: f.attempts,
            first_sent_us: f.first_sent_us,
            completed_us: now_us,
        })
    }

    /// `command` is answered without its ack: the stream it asked for is arriving
    /// (a SET_MESSAGE_INTERVAL whose ack was lost on a lossy link). Completes it as
    /// accepted with no MAV_RESULT, so the next request of the same MAV_CMD need not
    /// wait out the ack timeouts; `None` if it is not in flight. Safe on a link that
    /// keeps order: an autopilot acks on receipt and streams after, so the data
    /// comes after the ack unless the ack was lost (a reordering link could pair a
    /// late ack with the next request of the same MAV_CMD).
    pub fn answered(&mut self, now_us: MonitorUs, command: &Command) -> Option<Completion> {
        let index = self.in_flight.iter().position(|f| f.command == *command)?;
        let f = self.in_flight.remove(index);
        Some(Completion {
            command: f.command,
            outcome: Outcome::Accepted,
            result: None,
            attempts: f.attempts,
            first_sent_us: f.first_sent_us,
            completed_us: now_us,
        })
    }

    /// Advance to `now_us`: resends due (confirmation incremented) and timeouts, in
    /// submission order, appended to `events`.
    pub fn poll(&mut self, now_us: MonitorUs, events: &mut Vec<Event>) {
        let config = self.config;
        let mut i = 0;
        while i < self.in_flight.len() {
            let f = &mut self.in_flight[i];
            if now_us < f.deadline_us {
                i += 1;
                continue;
            }
            if !f.in_progress && f.attempts < f.budget {
                let confirmation = f.attempts;
                f.attempts += 1;
                f.deadline_us = now_us.saturating_add(config.ack_timeout_us);
                events.push(Event::Transmit(Transmit {
                    command: f.command,
                    target: f.target,
                    confirmation,
                }));
                i += 1;
            } else {
                let f = self.in_flight.remove(i);
                events.push(Event::Completed(Completion {
                    command: f.command,
                    outcome: Outcome::TimedOut,
                    result: None,
                    attempts: f.attempts,
                    first_sent_us: f.first_sent_us,
                    completed_us: now_us,
                }));
            }
        }
    }

    /// After a link outage: every command in flight is transmitted again now, with
    /// `confirmation` counting on and a fresh set of `max_attempts` transmissions
    /// (an outage is not the autopilot's refusal). Events go to `events`.
    pub fn resume(&mut self, now_us: MonitorUs, events: &mut Vec<Event>) {
        let config = self.config;
        for f in &mut self.in_flight {
            let confirmation = f.attempts;
            f.attempts = f.attempts.saturating_add(1);
            f.budget = confirmation.saturating_add(config.max_attempts);
            f.in_progress = false;
            f.in_progress_since_us = None;
            f.deadline_us = now_us.saturating_add(config.ack_timeout_us);
            events.push(Event::Transmit(Transmit {
                command: f.command,
                target: f.target,
                confirmation,
            }));
        }
    }

    /// Forget every command in flight (shutdown, or link lost and the policy decides
    /// to start over); returns them.
    pub fn clear(&mut self) -> Vec<Command> {
        self.in_flight.drain(..).map(|f| f.command).collect()
    }
}

impl Outcome {
    fn from_result(r: CommandResult) -> Option<Self> {
        match r {
            CommandResult::Accepted => Some(Self::Accepted),
            CommandResult::Denied | CommandResult::TemporarilyRejected => Some(Self::Denied),
            CommandResult::Failed | CommandResult::Cancelled | CommandResult::NotInControl => {
                Some(Self::Failed)
            }
            CommandResult::Unsupported
            | CommandResult::CommandLongOnly
            | CommandResult::CommandIntOnly
            | CommandResult::UnsupportedFrame => Some(Self::Unsupported),
            CommandResult::InProgress => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::vocab::CopterMode;

    fn m(us: u64) -> MonitorUs {
        MonitorUs::from_us(us)
    }

    const US: Identity = Identity {
        system_id: 1,
        component_id: 191,
    };
    const T: Target = Target {
        system_id: 1,
        component_id: 1,
    };
    const EKF2: Command = Command::SetEkfSourceSet { set: 2 };

    fn ack(command: &Command, result: CommandResult) -> CommandAck {
        CommandAck {
            system_id: 1,
            component_id: 1,
            command_id: command.command_id(),
            result,
            progress: 0,
            result_param2: 0,
            target_system: 1,
            target_component: 191,
        }
    }

    fn tracker() -> CommandTracker {
        CommandTracker::new(
            US,
            CommandConfig {
                ack_timeout_us: 1_000,
                max_attempts: 3,
                in_progress_timeout_us: 5_000,
            },
        )
    }

    #[test]
    fn answered_by_its_data_completes_without_a_result_and_stops_the_resends() {
        let mut t = tracker();
        let gps = crate::link::vocab::Stream::GpsRawInt.at_interval(200_000);
        t.submit(m(0), T, gps).unwrap();
        assert_eq!(t.answered(m(1_500), &EKF2), None, "not in flight");
        let mut ev = Vec::new();
        t.poll(m(1_000), &mut ev);
        assert_eq!(ev.len(), 1, "one resend before the data: {ev:?}");
        let done = t.answered(m(1_500), &gps).unwrap();
        assert_eq!(
            (done.outcome, done.result, done.attempts, done.completed_us),
            (Outcome::Accepted, None, 2, m(1_500))
        );
        assert_eq!(t.in_flight_count(), 0);
        ev.clear();
        t.poll(m(10_000), &mut ev);
        assert!(ev.is_empty(), "{ev:?}");
        assert_eq!(
            t.on_ack(m(10_000), &ack(&gps, CommandResult::Accepted)),
            None
        );
    }

    #[test]
    fn accepted_on_first_ack() {
        let mut t = tracker();
        let tx = t.submit(m(0), T, EKF2).unwrap();
        assert_eq!(tx.confirmation, 0);
        let done = t
            .on_ack(m(400), &ack(&EKF2, CommandResult::Accepted))
            .unwrap();
        assert_eq!(done.outcome, Outcome::Accepted);
        assert_eq!(
            (done.attempts, done.first_sent_us, done.completed_us),
            (1, m(0), m(400))
        );
        assert!(!done.outcome.needs_escalation());
        assert_eq!(t.in_flight_count(), 0);
    }

    #[test]
    fn resends_with_incremented_confirmation_then_times_out() {
        let mut t = tracker();
        t.submit(m(0), T, EKF2).unwrap();
        let mut ev = Vec::new();
        t.poll(m(999), &mut ev);
        assert!(ev.is_empty(), "not due yet");
        t.poll(m(1_000), &mut ev);
        assert!(matches!(
            ev[..],
            [Event::Transmit(Transmit {
                confirmation: 1,
                ..
            })]
        ));
        ev.clear();
        t.poll(m(1_500), &mut ev);
        assert!(ev.is_empty());
        t.poll(m(2_000), &mut ev);
        assert!(matches!(
            ev[..],
            [Event::Transmit(Transmit {
                confirmation: 2,
                ..
            })]
        ));
        ev.clear();
        t.poll(m(3_000), &mut ev);
        let [Event::Completed(c)] = ev[..] else {
            panic!("expected a timeout, got {ev:?}");
        };
        assert_eq!(
            (c.outcome, c.attempts, c.result),
            (Outcome::TimedOut, 3, None)
        );
        assert!(c.outcome.needs_escalation());
        assert!(!t.is_in_flight(EKF2.command_id()));
    }

    #[test]
    fn no_two_of_the_same_command_in_flight() {
        let mut t = tracker();
        t.submit(m(0), T, Command::SetMode(CopterMode::Brake))
            .unwrap();
        assert_eq!(
            t.submit(m(10), T, Command::SetMode(CopterMode::Rtl)),
            Err(CommandError::AlreadyInFlight { command_id: 176 })
        );
        // A different command may fly alongside.
        assert!(t.submit(m(10), T, EKF2).is_ok());
        assert_eq!(t.in_flight_count(), 2);
    }

    #[test]
    fn denied_failed_unsupported_map_and_escalate() {
        for (result, outcome) in [
            (CommandResult::Denied, Outcome::Denied),
            (CommandResult::TemporarilyRejected, Outcome::Denied),
            (CommandResult::Failed, Outcome::Failed),
            (CommandResult::Unsupported, Outcome::Unsupported),
        ] {
            let mut t = tracker();
            t.submit(m(0), T, EKF2).unwrap();
            let c = t.on_ack(m(5), &ack(&EKF2, result)).unwrap();
            assert_eq!(c.outcome, outcome);
            assert!(c.outcome.needs_escalation());
        }
    }

    #[test]
    fn in_progress_stops_resends_and_extends_the_wait() {
        let mut t = tracker();
        t.submit(m(0), T, EKF2).unwrap();
        assert_eq!(
            t.on_ack(m(500), &ack(&EKF2, CommandResult::InProgress)),
            None
        );
        let mut ev = Vec::new();
        t.poll(m(2_000), &mut ev);
        assert!(ev.is_empty(), "no resend while in progress: {ev:?}");
        let c = t
            .on_ack(m(4_000), &ack(&EKF2, CommandResult::Accepted))
            .unwrap();
        assert_eq!((c.outcome, c.attempts), (Outcome::Accepted, 1));
        // And an in-progress command that never finishes times out.
        t.submit(m(10_000), T, EKF2).unwrap();
        t.on_ack(m(10_100), &ack(&EKF2, CommandResult::InProgress));
        t.poll(m(15_100), &mut ev);
        assert!(matches!(
            ev[..],
            [Event::Completed(Completion {
                outcome: Outcome::TimedOut,
                ..
            })]
        ));
    }

    #[test]
    fn acks_for_others_or_other_commands_are_ignored() {
        let mut t = tracker();
        t.submit(m(0), T, EKF2).unwrap();
        let mut other = ack(&EKF2, CommandResult::Accepted);
        other.target_component = 190; // a GCS's ack
        assert_eq!(t.on_ack(m(1), &other), None);
        let mut wrong_sys = ack(&EKF2, CommandResult::Accepted);
        wrong_sys.system_id = 2;
        assert_eq!(t.on_ack(m(1), &wrong_sys), None);
        let mode = Command::SetMode(CopterMode::Land);
        assert_eq!(t.on_ack(m(1), &ack(&mode, CommandResult::Accepted)), None);
        assert!(t.is_in_flight(EKF2.command_id()));
        // A MAVLink 1 ack (no target fields) is accepted.
        let mut v1 = ack(&EKF2, CommandResult::Accepted);
        v1.target_system = 0;
        v1.target_component = 0;
        assert!(t.on_ack(m(2), &v1).is_some());
    }

    #[test]
    fn in_progress_acks_cannot_hold_a_command_forever() {
        let mut t = tracker();
        t.submit(m(0), T, EKF2).unwrap();
        let mut ev = Vec::new();
        // An IN_PROGRESS ack every 2 ms (the in-progress wait is 5 ms).
        for k in 0..10u64 {
            assert!(
                t.on_ack(m(100 + 2_000 * k), &ack(&EKF2, CommandResult::InProgress))
                    .is_none()
            );
            t.poll(m(100 + 2_000 * k + 1), &mut ev);
            if !ev.is_empty() {
                break;
            }
        }
        assert!(
            matches!(
                ev[..],
                [Event::Completed(Completion {
                    outcome: Outcome::TimedOut,
                    ..
                })]
            ),
            "{ev:?}"
        );
        assert_eq!(t.in_flight_count(), 0);
    }

    #[test]
    fn an_ack_from_another_component_is_not_the_answer() {
        let mut t = tracker();
        t.submit(m(0), T, EKF2).unwrap();
        let mut forged = ack(&EKF2, CommandResult::Accepted);
        forged.component_id = 190;
        assert!(t.on_ack(m(10), &forged).is_none());
        assert_eq!(t.in_flight_count(), 1);
        assert!(
            t.on_ack(m(20), &ack(&EKF2, CommandResult::Accepted))
                .is_some()
        );
    }

    #[test]
    fn resume_resends_with_a_fresh_budget() {
        let mut t = tracker();
        t.submit(m(0), T, EKF2).unwrap();
        let mut ev = Vec::new();
        t.poll(m(1_000), &mut ev); // second transmission
        ev.clear();
        // The link was lost here; on its return everything in flight goes again.
        t.resume(m(50_000), &mut ev);
        assert!(matches!(
            ev[..],
            [Event::Transmit(Transmit {
                confirmation: 2,
                ..
            })]
        ));
        ev.clear();
        // ... and has max_attempts more transmissions before it times out.
        t.poll(m(51_000), &mut ev);
        t.poll(m(52_000), &mut ev);
        assert_eq!(ev.len(), 2, "{ev:?}");
        assert!(matches!(
            ev[1],
            Event::Transmit(Transmit {
                confirmation: 4,
                ..
            })
        ));
        ev.clear();
        t.poll(m(53_000), &mut ev);
        assert!(matches!(
            ev[..],
            [Event::Completed(Completion {
                outcome: Outcome::TimedOut,
                attempts: 5,
                ..
            })]
        ));
    }
}
