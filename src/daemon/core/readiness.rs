//! The readiness probe at connect: after the vehicle's first autopilot HEARTBEAT
//! the core asks for the parameters the response policy needs (PARAM_REQUEST_READ
//! by name, the missing ones again each [`ROUND_US`], [`ROUNDS`] rounds), and once
//! every one is answered, or [`WAIT_US`] after the first request, judges them
//! ([`crate::monitor::readiness`]) exactly once: each finding logged (info when
//! ready, warn otherwise), a STATUSTEXT per wrong parameter and one per step with
//! unanswered ones, one `readiness` line in the
//! decision log. Time is the core's `now_us`, so a replayed recording judges at
//! the same frame as the live run did.

use std::collections::BTreeMap;
use std::time::Duration;

use crate::link::frame::Outbox;
use crate::link::vocab::{FlightStack, ParamEncoding, ParamValue, Target};
use crate::monitor::Policy;
use crate::monitor::readiness::{self, Finding};
use crate::time::MonitorUs;

/// How long the answers are waited for after the first request (µs).
pub const WAIT_US: u64 = 3_000_000;
/// Rounds of requests within [`WAIT_US`].
pub const ROUNDS: u64 = 3;
/// Time between rounds (µs).
pub const ROUND_US: u64 = WAIT_US / ROUNDS;

/// The probe's state.
#[derive(Debug, Clone)]
pub(super) struct Probe {
    policy: Policy,
    names: Vec<&'static str>,
    answers: BTreeMap<String, Option<f32>>,
    /// The autopilot asked, and when the first round went.
    started: Option<(Target, MonitorUs)>,
    rounds: u64,
    done: bool,
    /// The vehicle's flight stack: which table, which value encoding.
    stack: FlightStack,
}

impl Probe {
    /// A probe for `policy` (nothing asked until [`Probe::start`]).
    pub(super) fn new(policy: Policy) -> Self {
        let names = readiness::needed_params(&policy);
        let answers = names.iter().map(|n| ((*n).to_owned(), None)).collect();
        Self {
            policy,
            names,
            answers,
            started: None,
            rounds: 0,
            done: false,
            stack: FlightStack::ArduPilot,
        }
    }

    /// The vehicle's flight stack (before [`Probe::start`]; later calls do nothing):
    /// PX4's table and bytewise values for PX4.
    pub(super) fn set_stack(&mut self, stack: FlightStack) {
        if self.started.is_some() || self.stack == stack {
            return;
        }
        self.stack = stack;
        self.names = readiness::needed_params_for(&self.policy, stack);
        self.answers = self.names.iter().map(|n| ((*n).to_owned(), None)).collect();
    }

    /// The first round of requests to `autopilot` (once; later calls do nothing).
    pub(super) fn start(&mut self, now_us: MonitorUs, autopilot: Target, out: &mut Outbox) {
        if self.started.is_none() && !self.done {
            self.started = Some((autopilot, now_us));
            self.request(autopilot, out);
        }
    }

    fn request(&mut self, to: Target, out: &mut Outbox) {
        self.rounds += 1;
        for name in &self.names {
            if self.answers.get(*name).is_some_and(Option::is_none)
                && let Err(e) = out.param_request_read(to, name)
            {
                tracing::debug!(%e, "readiness: request not built");
            }
        }
    }

    /// A PARAM_VALUE from the vehicle; returns whether it was one the probe asked.
    pub(super) fn on_param(&mut self, to: Target, p: &ParamValue) -> bool {
        if self.done || p.component_id != to.component_id {
            return false;
        }
        match self.answers.get_mut(&p.name) {
            Some(slot) => {
                let encoding = match self.stack {
                    FlightStack::ArduPilot => ParamEncoding::CCast,
                    FlightStack::Px4 => ParamEncoding::Bytewise,
                };
                *slot = Some(encoding.decode(p.param_type, p.value) as f32);
                true
            }
            None => false,
        }
    }

    /// The autopilot asked, if started.
    pub(super) fn target(&self) -> Option<Target> {
        self.started.map(|(t, _)| t)
    }

    /// Resend the missing ones when a round is due; the findings once, when all are
    /// answered or the wait is over.
    pub(super) fn poll(&mut self, now_us: MonitorUs, out: &mut Outbox) -> Option<Vec<Finding>> {
        let (to, t0) = self.started?;
        if self.done {
            return None;
        }
        let elapsed = now_us.saturating_sub(t0);
        let all = self.answers.values().all(Option::is_some);
        if all || elapsed >= WAIT_US {
            self.done = true;
            return Some(readiness::assess_for(
                &self.policy,
                &self.answers,
                Duration::from_micros(WAIT_US),
                self.stack,
            ));
        }
        if self.rounds < ROUNDS && elapsed >= self.rounds * ROUND_US {
            self.request(to, out);
        }
        None
    }
}
