//! Reading the autopilot's parameters over a live link, for the readiness check
//! (`driftguard monitor --check`, [`crate::monitor::readiness`] judges the
//! answers): wait for the vehicle's autopilot HEARTBEAT (bounded; our own
//! HEARTBEAT goes out at 1 Hz meanwhile, so that a `udpin` autopilot learns our
//! address), then ask for each parameter by name with PARAM_REQUEST_READ, asking
//! again for the ones still missing, a bounded number of times.
//!
//! Guarantees: every wait is bounded (the link's receive timeout inside
//! [`CheckTiming`]'s deadlines); a parameter not answered within
//! [`CheckTiming::param_wait`] is reported as not answered (`None`), never guessed;
//! only the vehicle's autopilot component's PARAM_VALUE counts (the decoder drops
//! other systems); nothing is ever written to the autopilot (reads only).

use std::collections::BTreeMap;
use std::time::Duration;

use thiserror::Error;
use tokio::time::Instant;

use super::shell::{SEND_TIMEOUT, TIMER_PERIOD};
use crate::link::frame::Outbox;
use crate::link::telemetry::{Decoded, TelemetryDecoder};
use crate::link::transport::{ErrorClass, Link, LinkError};
use crate::link::vocab::{FlightStack, Identity, ParamEncoding, Target, TargetSystem, Telemetry};

/// The bounds of a check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CheckTiming {
    /// How long to wait for the autopilot's first HEARTBEAT.
    pub heartbeat_wait: Duration,
    /// How long to wait for all the parameters, requests repeated included.
    pub param_wait: Duration,
    /// How many times a parameter is asked for (spread evenly over `param_wait`).
    pub attempts: u32,
}

impl Default for CheckTiming {
    /// 10 s for the HEARTBEAT, 3 s for the parameters in 3 rounds of requests.
    fn default() -> Self {
        Self {
            heartbeat_wait: Duration::from_secs(10),
            param_wait: Duration::from_secs(3),
            attempts: 3,
        }
    }
}

/// Why a check could not read the parameters.
#[derive(Debug, Error)]
pub enum CheckError {
    /// No autopilot HEARTBEAT within the bound.
    #[error("no HEARTBEAT on {address} in {secs} s")]
    NoHeartbeat {
        /// The link's connection string.
        address: String,
        /// The bound (s).
        secs: u64,
    },
    /// The link failed for good.
    #[error("{0}")]
    Link(#[from] LinkError),
    /// A parameter name cannot be sent.
    #[error("{0}")]
    Encode(#[from] crate::link::encode::EncodeError),
}

/// What the autopilot answered.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamAnswers {
    /// The vehicle's system id (from its HEARTBEAT).
    pub system_id: u8,
    /// Every parameter asked for: its value (PX4's bytewise integers decoded), or
    /// `None` when not answered.
    pub values: BTreeMap<String, Option<f32>>,
    /// The vehicle's flight stack (from its HEARTBEAT).
    pub stack: FlightStack,
    /// How long the parameters were waited for.
    pub waited: Duration,
}

/// Send what `out` holds; a peer not heard yet (`udpin`) or a transient error is
/// not fatal (the next round sends again).
async fn flush(link: &Link, identity: Identity, out: &mut Outbox) -> Result<(), CheckError> {
    let header = identity.header(0);
    for m in out.drain() {
        match tokio::time::timeout(SEND_TIMEOUT, link.send_as(header, &m)).await {
            Ok(Err(e)) if e.class() == ErrorClass::Fatal => return Err(e.into()),
            Ok(Err(e)) => tracing::debug!(%e, "readiness: send failed"),
            Err(_) => tracing::debug!("readiness: send timed out"),
            Ok(Ok(_)) => {}
        }
    }
    Ok(())
}

/// One decoded telemetry record, or `None` at a quiet or transient receive.
async fn next(
    link: &Link,
    decoder: &mut TelemetryDecoder,
    until: Instant,
) -> Result<Option<Telemetry>, CheckError> {
    let left = until.saturating_duration_since(Instant::now());
    let Ok(received) = tokio::time::timeout(left, link.recv()).await else {
        return Ok(None);
    };
    match received {
        Ok(r) => Ok(match decoder.decode(&r.header, &r.message) {
            Ok(Decoded::Telemetry(t)) => Some(t),
            _ => None,
        }),
        Err(e) if e.class() == ErrorClass::Fatal => Err(e.into()),
        Err(_) => Ok(None),
    }
}

/// Wait for the autopilot's HEARTBEAT; returns its system and component ids and
/// flight stack.
async fn autopilot(
    link: &Link,
    decoder: &mut TelemetryDecoder,
    wait: Duration,
) -> Result<(u8, u8, FlightStack), CheckError> {
    let deadline = Instant::now() + wait;
    let mut next_beat = Instant::now();
    let mut out = Outbox::default();
    while Instant::now() < deadline {
        if Instant::now() >= next_beat {
            out.heartbeat();
            flush(link, link.identity(), &mut out).await?;
            next_beat += TIMER_PERIOD;
        }
        if let Some(Telemetry::Heartbeat(hb)) = next(link, decoder, next_beat.min(deadline)).await?
        {
            return Ok((
                hb.system_id,
                hb.component_id,
                FlightStack::for_autopilot(hb.autopilot),
            ));
        }
    }
    Err(CheckError::NoHeartbeat {
        address: link.address().to_owned(),
        secs: wait.as_secs(),
    })
}

/// Read `names` from the vehicle's autopilot (see the module documentation).
///
/// # Errors
/// [`CheckError::NoHeartbeat`] when no autopilot of `target` is heard within
/// [`CheckTiming::heartbeat_wait`]; [`CheckError::Link`] on a fatal link error;
/// [`CheckError::Encode`] for a name that is no parameter name.
pub async fn read_params(
    link: &Link,
    target: TargetSystem,
    names: &[&str],
    timing: CheckTiming,
) -> Result<ParamAnswers, CheckError> {
    read_params_for(link, target, |_| names.to_vec(), timing).await
}

/// As [`read_params`], the names chosen by the vehicle's flight stack once its
/// HEARTBEAT is heard (`names_for`, e.g. [`crate::monitor::readiness::needed_params_for`]).
///
/// # Errors
/// As [`read_params`].
pub async fn read_params_for<'a>(
    link: &Link,
    target: TargetSystem,
    names_for: impl Fn(FlightStack) -> Vec<&'a str>,
    timing: CheckTiming,
) -> Result<ParamAnswers, CheckError> {
    let mut decoder = TelemetryDecoder::new(target);
    let (system_id, component_id, stack) =
        autopilot(link, &mut decoder, timing.heartbeat_wait).await?;
    let names = names_for(stack);
    let encoding = match stack {
        FlightStack::ArduPilot => ParamEncoding::CCast,
        FlightStack::Px4 => ParamEncoding::Bytewise,
    };
    let identity = Identity::companion(system_id);
    let to = Target {
        system_id,
        component_id,
    };
    let mut values: BTreeMap<String, Option<f32>> =
        names.iter().map(|n| ((*n).to_owned(), None)).collect();
    let start = Instant::now();
    let round = timing.param_wait / timing.attempts.max(1);
    let mut out = Outbox::default();
    for attempt in 1..=timing.attempts.max(1) {
        let missing: Vec<&str> = names
            .iter()
            .copied()
            .filter(|n| values.get(*n).is_some_and(Option::is_none))
            .collect();
        if missing.is_empty() {
            break;
        }
        out.heartbeat();
        for name in &missing {
            out.param_request_read(to, name)?;
        }
        flush(link, identity, &mut out).await?;
        let until = start + round * attempt;
        while Instant::now() < until && values.values().any(Option::is_none) {
            if let Some(Telemetry::ParamValue(p)) = next(link, &mut decoder, until).await?
                && p.component_id == component_id
                && let Some(slot) = values.get_mut(&p.name)
            {
                *slot = Some(encoding.decode(p.param_type, p.value) as f32);
            }
        }
    }
    Ok(ParamAnswers {
        system_id,
        values,
        stack,
        waited: timing.param_wait,
    })
}
