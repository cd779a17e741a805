//! Ask until answered: the streams and the one-shot messages the tick needs are
//! requested until they arrive, with a bounded back-off, and asked for again after a
//! link loss or an autopilot reboot ([`Requests::restart`]).
//!
//! Each wanted message is a request (SET_MESSAGE_INTERVAL for a stream,
//! REQUEST_MESSAGE for HOME_POSITION) with a state:
//! - *to send* → handed to the command protocol by [`Requests::due`];
//! - *sent* → its COMMAND_ACK decides: accepted → *waiting for data*; denied,
//!   unsupported or failed → *refused* (the autopilot said no: not asked again until
//!   a restart); timed out → *to send* again after the back-off;
//! - *waiting for data*: a required message (GPS_RAW_INT, GLOBAL_POSITION_INT,
//!   HOME_POSITION: without them there is no tick) that has not arrived one back-off
//!   after its ack is requested again; the others are left alone (ADS-B streams
//!   nothing without traffic; SIM_STATE exists only in simulators);
//! - *satisfied*: the message arrived;
//! - *standby*: a fallback ([`Requests::with_fallback`]) waits until the stream it
//!   stands in for is refused, and is then *to send* (the IMU: HIGHRES_IMU, refused →
//!   SCALED_IMU, refused → RAW_IMU). A restart puts it back on standby.
//!
//! The optional streams (everything but the three required ones: ADS-B, SIM_STATE,
//! EKF status, the IMU, ATTITUDE, SCALED_PRESSURE) are asked for with the same
//! retries on a lost ack, but a refusal or silence after an accepted ack is final
//! until the next restart, and nothing about them can stop the tick or make the
//! monitor say "not monitoring" (a vehicle without them only loses the `ins` check).
//!
//! The back-off starts at [`FIRST_BACKOFF_US`] and doubles per unanswered attempt up to
//! [`MAX_BACKOFF_US`]: a lost link is not flooded, and a request lost in a glitch is
//! asked for again within seconds.

use crate::link::vocab::{Command, Outcome, Stream};
use crate::time::MonitorUs;

/// First wait before a request is repeated, µs.
pub const FIRST_BACKOFF_US: u64 = 2_000_000;
/// Longest wait between two repeats, µs.
pub const MAX_BACKOFF_US: u64 = 30_000_000;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    ToSend,
    Sent,
    Waiting,
    Satisfied,
    Refused,
    Standby,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Want {
    stream: Stream,
    /// `Some(interval)`: SET_MESSAGE_INTERVAL; `None`: REQUEST_MESSAGE once.
    interval_us: Option<i32>,
    required: bool,
    /// A fallback: on standby until this stream is refused.
    after: Option<Stream>,
    state: State,
    next_us: MonitorUs,
    backoff_us: u64,
}

impl Want {
    fn command(&self) -> Command {
        match self.interval_us {
            Some(us) => self.stream.at_interval(us),
            None => self.stream.request_once(),
        }
    }
}

/// The requests of one link (see the module doc).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Requests {
    items: Vec<Want>,
}

impl Requests {
    /// The requests, in the order they are first sent: the estimator, traffic,
    /// ground truth and EKF status streams as configured (`None` = not requested),
    /// HOME_POSITION once, and GPS_RAW_INT last (the tick's clock: when the ticks
    /// start, the other inputs already stream; [`Self::with_optional`] inserts
    /// before it).
    #[must_use]
    pub fn new(streams: &[(Stream, Option<i32>)], gps_raw_int_us: Option<i32>) -> Self {
        let mut items: Vec<Want> = streams
            .iter()
            .filter_map(|&(stream, interval)| {
                interval.map(|us| Want {
                    stream,
                    interval_us: Some(us),
                    required: stream == Stream::GlobalPositionInt,
                    after: None,
                    state: State::ToSend,
                    next_us: MonitorUs::ZERO,
                    backoff_us: FIRST_BACKOFF_US,
                })
            })
            .collect();
        items.push(Want {
            stream: Stream::HomePosition,
            interval_us: None,
            required: true,
            after: None,
            state: State::ToSend,
            next_us: MonitorUs::ZERO,
            backoff_us: FIRST_BACKOFF_US,
        });
        if let Some(us) = gps_raw_int_us {
            items.push(Want {
                stream: Stream::GpsRawInt,
                interval_us: Some(us),
                required: true,
                after: None,
                state: State::ToSend,
                next_us: MonitorUs::ZERO,
                backoff_us: FIRST_BACKOFF_US,
            });
        }
        Self { items }
    }

    /// Add the optional stream `stream` every `interval_us` (`None`: not requested),
    /// before GPS_RAW_INT (the tick's clock) and after everything else: an optional
    /// input of the tick (the IMU, ATTITUDE, SCALED_PRESSURE) then streams before
    /// the ticks start, so the `ins` filter starts on the first fix exactly as
    /// `eval` starts it in-process. Asked for after GPS_RAW_INT, the inertial
    /// streams of the lockstep SITL begin one and two ticks after the first fix,
    /// the filter starts two ticks late and its statistic differs from `eval`'s by
    /// up to 0.3 on the same seed (measured with `tests/e2e_rehearse.rs`). The price: an autopilot that never answers one
    /// of these requests delays GPS_RAW_INT's by the command's attempts (the
    /// autopilots answer SET_MESSAGE_INTERVAL, UNSUPPORTED included, and stream
    /// GPS_RAW_INT by default anyway).
    #[must_use]
    pub fn with_optional(mut self, stream: Stream, interval_us: Option<i32>) -> Self {
        if let Some(us) = interval_us {
            let at = self
                .items
                .iter()
                .position(|w| w.stream == Stream::GpsRawInt)
                .unwrap_or(self.items.len());
            self.items.insert(
                at,
                Want {
                    stream,
                    interval_us: Some(us),
                    required: false,
                    after: None,
                    state: State::ToSend,
                    next_us: MonitorUs::ZERO,
                    backoff_us: FIRST_BACKOFF_US,
                },
            );
        }
        self
    }

    /// Add the optional stream `stream` every `interval_us`, asked for only once
    /// `after` is refused (appended after everything else).
    #[must_use]
    pub fn with_fallback(mut self, stream: Stream, interval_us: i32, after: Stream) -> Self {
        self.items.push(Want {
            stream,
            interval_us: Some(interval_us),
            required: false,
            after: Some(after),
            state: State::Standby,
            next_us: MonitorUs::ZERO,
            backoff_us: FIRST_BACKOFF_US,
        });
        self
    }

    /// (Re)connected, recovered, or the autopilot rebooted: ask for everything again.
    pub fn restart(&mut self, now_us: MonitorUs) {
        for w in &mut self.items {
            w.state = if w.after.is_some() {
                State::Standby
            } else {
                State::ToSend
            };
            w.next_us = now_us;
            w.backoff_us = FIRST_BACKOFF_US;
        }
    }

    /// The link is back after an outage (the autopilot did not reboot: a reboot is
    /// [`Self::restart`]): what was not yet answered is asked for again now; a
    /// request in flight stays with the command protocol (which resends it); a
    /// refusal stands; a one-shot message that came is kept; a stream that had
    /// arrived is not asked for again unless it
    /// stays away — it waits for its data (a required one is asked for again one
    /// back-off later if none comes). Re-asking every stream would make a start-up
    /// link loss at 30 % loss each way (three 1 Hz heartbeats lost in a row) queue
    /// all ten requests again behind the one still unanswered: measured, the first
    /// tick then comes at 15 s.
    pub fn recover(&mut self, now_us: MonitorUs) {
        for w in &mut self.items {
            match w.state {
                // A one-shot message (HOME_POSITION) that came is known.
                State::Satisfied if w.interval_us.is_none() => {}
                State::Satisfied => {
                    w.state = State::Waiting;
                    w.next_us = now_us.saturating_add(FIRST_BACKOFF_US);
                    w.backoff_us = FIRST_BACKOFF_US;
                }
                State::Waiting | State::ToSend => {
                    w.state = State::ToSend;
                    w.next_us = now_us;
                    w.backoff_us = FIRST_BACKOFF_US;
                }
                State::Sent | State::Refused | State::Standby => {}
            }
        }
    }

    /// The requests due at `now_us`, in order (each is then *sent*).
    pub fn due(&mut self, now_us: MonitorUs, out: &mut Vec<Command>) {
        for w in &mut self.items {
            let due = match w.state {
                State::ToSend => now_us >= w.next_us,
                State::Waiting => w.required && now_us >= w.next_us,
                State::Sent | State::Satisfied | State::Refused | State::Standby => false,
            };
            if due {
                w.state = State::Sent;
                out.push(w.command());
            }
        }
    }

    /// The command protocol's answer to one of our requests.
    pub fn on_outcome(&mut self, now_us: MonitorUs, command: &Command, outcome: Outcome) {
        let Some(w) = self
            .items
            .iter_mut()
            .find(|w| w.state == State::Sent && w.command() == *command)
        else {
            return;
        };
        match outcome {
            Outcome::Accepted => {
                w.state = State::Waiting;
                w.next_us = now_us.saturating_add(w.backoff_us);
                w.backoff_us = w.backoff_us.saturating_mul(2).min(MAX_BACKOFF_US);
            }
            Outcome::TimedOut => {
                w.state = State::ToSend;
                w.next_us = now_us.saturating_add(w.backoff_us);
                w.backoff_us = w.backoff_us.saturating_mul(2).min(MAX_BACKOFF_US);
            }
            Outcome::Denied | Outcome::Failed | Outcome::Unsupported => {
                w.state = State::Refused;
                let refused = w.stream;
                for f in &mut self.items {
                    if f.state == State::Standby && f.after == Some(refused) {
                        f.state = State::ToSend;
                        f.next_us = now_us;
                    }
                }
            }
        }
    }

    /// The request for `stream` waiting for its answer (sent, not yet acked), if any.
    #[must_use]
    pub fn sent(&self, stream: Stream) -> Option<Command> {
        self.items
            .iter()
            .find(|w| w.stream == stream && w.state == State::Sent)
            .map(Want::command)
    }

    /// Whether `stream` was refused since the last restart.
    #[must_use]
    pub fn refused(&self, stream: Stream) -> bool {
        self.items
            .iter()
            .any(|w| w.stream == stream && w.state == State::Refused)
    }

    /// A message of `stream` arrived.
    pub fn on_message(&mut self, stream: Stream) {
        for w in &mut self.items {
            if w.stream == stream && w.state != State::Refused {
                w.state = State::Satisfied;
            }
        }
    }

    /// Whether `stream` has arrived since the last restart.
    #[must_use]
    pub fn arrived(&self, stream: Stream) -> bool {
        self.items
            .iter()
            .any(|w| w.stream == stream && w.state == State::Satisfied)
    }

    /// The first required message that has not arrived yet, if any.
    #[must_use]
    pub fn missing_required(&self) -> Option<Stream> {
        self.items
            .iter()
            .find(|w| w.required && w.state != State::Satisfied)
            .map(|w| w.stream)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(us: u64) -> MonitorUs {
        MonitorUs::from_us(us)
    }

    fn requests() -> Requests {
        Requests::new(
            &[
                (Stream::GlobalPositionInt, Some(200_000)),
                (Stream::AdsbVehicle, Some(1_000_000)),
                (Stream::SimState, None),
            ],
            Some(200_000),
        )
    }

    #[test]
    fn a_recovery_asks_again_only_for_what_had_not_arrived() {
        let mut r = requests();
        let mut out = Vec::new();
        r.due(m(0), &mut out);
        for c in &out {
            r.on_outcome(m(0), c, Outcome::Accepted);
        }
        r.on_message(Stream::GlobalPositionInt);
        r.on_message(Stream::HomePosition);
        out.clear();
        r.recover(m(5_000_000));
        r.due(m(5_000_000), &mut out);
        assert_eq!(
            out,
            [
                Stream::AdsbVehicle.at_interval(1_000_000),
                Stream::GpsRawInt.at_interval(200_000),
            ],
            "the two that had not arrived, not the two streaming"
        );
        // A required stream that stays away after the recovery is asked for again.
        r.on_message(Stream::GpsRawInt);
        out.clear();
        r.due(m(5_000_000 + FIRST_BACKOFF_US), &mut out);
        assert_eq!(out, [Stream::GlobalPositionInt.at_interval(200_000)]);
        // A restart (a reboot) asks for everything.
        r.restart(m(9_000_000));
        out.clear();
        r.due(m(9_000_000), &mut out);
        assert_eq!(out.len(), 4);
    }

    #[test]
    fn first_everything_in_order_then_nothing_until_answered() {
        let mut r = requests();
        let mut out = Vec::new();
        r.due(m(0), &mut out);
        assert_eq!(
            out,
            [
                Stream::GlobalPositionInt.at_interval(200_000),
                Stream::AdsbVehicle.at_interval(1_000_000),
                Stream::HomePosition.request_once(),
                Stream::GpsRawInt.at_interval(200_000),
            ]
        );
        out.clear();
        r.due(m(10_000_000), &mut out);
        assert!(out.is_empty(), "sent: the protocol's answer decides");
    }

    #[test]
    fn a_timed_out_request_is_asked_again_with_backoff() {
        let mut r = requests();
        let mut out = Vec::new();
        r.due(m(0), &mut out);
        let home = Stream::HomePosition.request_once();
        let mut times = Vec::new();
        let mut now = 0;
        for _ in 0..6 {
            now += 3_000_000;
            r.on_outcome(m(now), &home, Outcome::TimedOut);
            // Poll every 100 ms until it is due again.
            loop {
                now += 100_000;
                out.clear();
                r.due(m(now), &mut out);
                if out.contains(&home) {
                    times.push(now);
                    break;
                }
            }
        }
        let waits: Vec<u64> = times
            .iter()
            .scan(0, |prev, &t| {
                let w = t - *prev;
                *prev = t;
                Some(w)
            })
            .collect();
        // 3 s until each timeout, then the back-off: 2, 4, 8, 16, 30, 30 s.
        assert_eq!(
            waits,
            [
                5_000_000, 7_000_000, 11_000_000, 19_000_000, 33_000_000, 33_000_000
            ]
        );
    }

    #[test]
    fn required_streams_are_asked_again_until_data_arrives() {
        let mut r = requests();
        let mut out = Vec::new();
        r.due(m(0), &mut out);
        let gps = Stream::GpsRawInt.at_interval(200_000);
        let adsb = Stream::AdsbVehicle.at_interval(1_000_000);
        r.on_outcome(m(100), &gps, Outcome::Accepted);
        r.on_outcome(m(100), &adsb, Outcome::Accepted);
        assert_eq!(r.missing_required(), Some(Stream::GlobalPositionInt));
        out.clear();
        r.due(m(2_000_100), &mut out);
        assert_eq!(
            out,
            [gps],
            "accepted but silent: asked again; ADS-B is not insisted on"
        );
        r.on_message(Stream::GpsRawInt);
        r.on_message(Stream::GlobalPositionInt);
        r.on_message(Stream::HomePosition);
        assert_eq!(r.missing_required(), None);
        out.clear();
        r.due(m(100_000_000), &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn refused_is_not_asked_again_until_a_restart() {
        let mut r = requests();
        let mut out = Vec::new();
        r.due(m(0), &mut out);
        let adsb = Stream::AdsbVehicle.at_interval(1_000_000);
        r.on_outcome(m(10), &adsb, Outcome::Unsupported);
        out.clear();
        r.due(m(100_000_000), &mut out);
        assert!(!out.contains(&adsb));
        r.restart(m(200_000_000));
        out.clear();
        r.due(m(200_000_000), &mut out);
        assert!(out.contains(&adsb));
    }

    #[test]
    fn a_refused_imu_falls_back_to_the_next_source_and_a_restart_starts_over() {
        let mut r = Requests::new(&[], Some(200_000))
            .with_optional(Stream::HighresImu, Some(20_000))
            .with_fallback(Stream::ScaledImu, 20_000, Stream::HighresImu)
            .with_fallback(Stream::RawImu, 20_000, Stream::ScaledImu);
        let hi = Stream::HighresImu.at_interval(20_000);
        let scaled = Stream::ScaledImu.at_interval(20_000);
        let raw = Stream::RawImu.at_interval(20_000);
        let mut out = Vec::new();
        r.due(m(0), &mut out);
        assert_eq!(
            out,
            [
                Stream::HomePosition.request_once(),
                hi,
                Stream::GpsRawInt.at_interval(200_000),
            ],
            "the optional IMU before the tick's clock"
        );
        r.on_outcome(m(10), &hi, Outcome::Unsupported);
        out.clear();
        r.due(m(10), &mut out);
        assert_eq!(out, [scaled]);
        r.on_outcome(m(20), &scaled, Outcome::Denied);
        out.clear();
        r.due(m(20), &mut out);
        assert_eq!(out, [raw]);
        // Optional: accepted and silent is never asked again, never "missing".
        r.on_outcome(m(30), &raw, Outcome::Accepted);
        r.on_message(Stream::GpsRawInt);
        r.on_message(Stream::HomePosition);
        assert_eq!(r.missing_required(), None);
        out.clear();
        r.due(m(100_000_000), &mut out);
        assert!(out.is_empty(), "{out:?}");
        r.restart(m(200_000_000));
        out.clear();
        r.due(m(200_000_000), &mut out);
        assert!(out.contains(&hi) && !out.contains(&scaled) && !out.contains(&raw));
    }
}
