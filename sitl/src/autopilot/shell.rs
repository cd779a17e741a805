//! The async shell around [`Autopilot`]: owns the connection, runs the
//! clock, sends HEARTBEAT at 1 Hz of wall time, stops on the shutdown future
//! or (optionally) at the world's outcome. Entry point: [`serve`].
//!
//! Structure: one task receives frames (`recv_raw`, then the dialect's
//! parser, so a payload that does not parse — an unknown enum value — is a
//! counted skip) and hands them over a bounded channel; the loop here waits
//! on that channel, the next timer (heartbeat, tick, lockstep timeout) and
//! the shutdown future, every wait bounded by the next deadline.
//!
//! # Lockstep
//! With [`Clock::Lockstep`] the world advances one tick when a tick message
//! ([`TickMessage`], by default SET_POSITION_TARGET_LOCAL_NED addressed to
//! us) arrives, and only then; the companion therefore sees tick k's
//! telemetry (GPS_RAW_INT last), computes, answers, and the SITL moves on to
//! k + 1. Rules:
//! - stamp the answer's `time_boot_ms` with the tick it answers
//!   (GPS_RAW_INT.time_usec / 1000, or GLOBAL_POSITION_INT.time_boot_ms), or
//!   send 0; a message stamped with the time of an EARLIER tick (a duplicate
//!   or a late answer) does not advance the world (counted as stale; a GUIDED
//!   setpoint is still obeyed as the velocity to hold);
//! - when no tick message comes within the timeout the world advances anyway
//!   (counted in [`ServeSummary::lockstep_timeouts`]: a deterministic run has
//!   none); the timeout runs only once a peer has been heard, so the SITL
//!   waits at step 0 for its companion;
//! - watch-mode companions that send no setpoints designate another message,
//!   e.g. `NAMED_VALUE_FLOAT:q` (one NAMED_VALUE_FLOAT named `q` per tick).
//!
//! Commands that arrive between two tick messages are applied before the
//! next tick, in arrival order; over one loopback UDP socket that order is
//! the companion's sending order, hence deterministic.

use super::core::{Autopilot, AutopilotKind, Counters, EpisodeReport};
use super::messages::MavMessage;
use super::transport::{Incoming, Transport};
use crate::world::World;
use mavlink::{Message, MessageData};
use std::future::Future;
use std::io;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio::time::Instant;

/// HEARTBEAT period (wall time).
pub const HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);
/// Default lockstep timeout.
pub const DEFAULT_LOCKSTEP_TIMEOUT: Duration = Duration::from_secs(1);
/// In real time, at most this many ticks are taken at once to catch up
/// after a stall; the rest of the backlog is dropped (the clock re-bases).
const MAX_CATCH_UP_TICKS: u32 = 10;

/// Errors of [`serve`].
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The connection string is not one the mavlink crate knows.
    #[error(
        "--connect {address:?}: {reason} (want udpin:, udpout:, tcpin:, tcpout: or serial:PORT:BAUD)"
    )]
    BadAddress { address: String, reason: String },
    /// Opening the connection failed.
    #[error("cannot open {address}: {source}")]
    Connect {
        address: String,
        #[source]
        source: io::Error,
    },
    /// A stream transport (TCP, serial) failed or closed.
    #[error("link failed: {source}")]
    Link {
        #[source]
        source: io::Error,
    },
    /// A tick message designation that names no MAVLink message.
    #[error(
        "--tick-message {0:?}: not a MAVLink message name (e.g. SET_POSITION_TARGET_LOCAL_NED or NAMED_VALUE_FLOAT:q)"
    )]
    BadTickMessage(String),
    /// A speed-up that is not a positive finite number.
    #[error("--speedup {0}: must be a positive number")]
    BadSpeedup(f64),
    /// The signing key file cannot be read or is malformed.
    #[error("--signing-key {path}: {reason}")]
    SigningKey { path: String, reason: String },
    /// A parameter to start with that the autopilot does not have.
    #[error("--param {0}: no such parameter (see PARAM_REQUEST_LIST)")]
    UnknownParam(String),
}

/// Parse signing key file content: exactly 32 raw bytes, or 64 hexadecimal
/// characters with optional surrounding whitespace (the same file the
/// companion takes; MAVProxy's `signing setup PASSPHRASE` key is the SHA-256
/// of the passphrase: `printf '%s' 'PASSPHRASE' | sha256sum | cut -d' ' -f1`).
pub fn parse_signing_key(content: &[u8]) -> Option<[u8; 32]> {
    if let Ok(raw) = <[u8; 32]>::try_from(content) {
        return Some(raw);
    }
    let text = content.trim_ascii();
    if text.len() != 64 {
        return None;
    }
    let mut key = [0u8; 32];
    for (out, pair) in key.iter_mut().zip(text.chunks_exact(2)) {
        let hi = char::from(pair[0]).to_digit(16)?;
        let lo = char::from(pair[1]).to_digit(16)?;
        *out = u8::try_from(hi * 16 + lo).ok()?;
    }
    Some(key)
}

/// Load a signing key file (see [`parse_signing_key`]).
///
/// # Errors
/// [`ServeError::SigningKey`] naming the path when unreadable or malformed.
pub fn load_signing_key(path: &std::path::Path) -> Result<[u8; 32], ServeError> {
    let err = |reason: String| ServeError::SigningKey {
        path: path.display().to_string(),
        reason,
    };
    let content = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    parse_signing_key(&content)
        .ok_or_else(|| err("expected 64 hex characters or 32 raw bytes".to_owned()))
}

/// Where to serve.
#[derive(Debug)]
pub enum LinkSpec {
    /// A connection string as the mavlink crate knows it (`udpin:HOST:PORT`,
    /// `udpout:HOST:PORT`, `tcpin:`, `tcpout:`, `serial:PORT:BAUD`).
    Address(String),
    /// An already bound UDP socket (tests and in-process rehearsals bind
    /// port 0): `inbound` = udpin semantics (answer whoever spoke last),
    /// else udpout (the socket must be connected to its peer).
    Udp {
        socket: std::net::UdpSocket,
        inbound: bool,
    },
}

/// The message whose arrival advances a lockstep tick.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TickMessage {
    /// MAVLink message id.
    pub message_id: u32,
    /// For NAMED_VALUE_FLOAT: only this name counts.
    pub name: Option<String>,
}

impl TickMessage {
    /// SET_POSITION_TARGET_LOCAL_NED (the fly-mode companion's setpoint).
    pub fn setpoint() -> TickMessage {
        TickMessage {
            message_id: mavlink::dialects::all::SET_POSITION_TARGET_LOCAL_NED_DATA::ID,
            name: None,
        }
    }

    /// Parse `NAME` or `NAMED_VALUE_FLOAT:VALUE_NAME`.
    ///
    /// # Errors
    /// [`ServeError::BadTickMessage`] for an unknown message name.
    pub fn parse(s: &str) -> Result<TickMessage, ServeError> {
        let (msg, name) = match s.split_once(':') {
            Some((m, n)) if !n.is_empty() && n.len() <= 10 => (m, Some(n.to_owned())),
            Some(_) => return Err(ServeError::BadTickMessage(s.to_owned())),
            None => (s, None),
        };
        let id = MavMessage::message_id_from_name(&msg.to_ascii_uppercase())
            .ok_or_else(|| ServeError::BadTickMessage(s.to_owned()))?;
        if name.is_some() && id != mavlink::dialects::all::NAMED_VALUE_FLOAT_DATA::ID {
            return Err(ServeError::BadTickMessage(s.to_owned()));
        }
        Ok(TickMessage {
            message_id: id,
            name,
        })
    }

    /// Does `msg` (to `system_id`) count as a tick message? Returns its
    /// `time_boot_ms` stamp (0 when it has none) if so.
    fn stamp(&self, msg: &MavMessage, system_id: u8) -> Option<u32> {
        if msg.message_id() != self.message_id {
            return None;
        }
        if let Some(t) = msg.target_system_id()
            && t != 0
            && t != system_id
        {
            return None;
        }
        match msg {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) => Some(s.time_boot_ms),
            MavMessage::NAMED_VALUE_FLOAT(n) => {
                let name = n.name.to_str().unwrap_or("");
                match &self.name {
                    Some(want) if want != name => None,
                    _ => Some(n.time_boot_ms),
                }
            }
            _ => Some(0),
        }
    }
}

/// How the world's clock runs.
#[derive(Debug, Clone, PartialEq)]
pub enum Clock {
    /// One tick per dt/speedup of wall time (speedup 1: real time).
    Realtime { speedup: f64 },
    /// One tick per tick message, or per `timeout` without one.
    Lockstep {
        timeout: Duration,
        tick: TickMessage,
    },
}

impl Clock {
    /// Lockstep on the companion's setpoints with the default timeout.
    pub fn lockstep() -> Clock {
        Clock::Lockstep {
            timeout: DEFAULT_LOCKSTEP_TIMEOUT,
            tick: TickMessage::setpoint(),
        }
    }
}

/// Everything [`serve`] needs.
#[derive(Debug)]
pub struct ServeConfig {
    /// The episode (scenario, attack and seed are fixed in it).
    pub world: World,
    /// Where to serve.
    pub link: LinkSpec,
    /// The clock.
    pub clock: Clock,
    /// Return at the world's outcome (after its STATUSTEXT went out) instead
    /// of hovering on.
    pub exit_on_outcome: bool,
    /// MAVLink 2 signing secret: sign what we send, accept only frames
    /// signed with it.
    pub signing_key: Option<[u8; 32]>,
    /// Our system id (component is always 1, the autopilot).
    pub system_id: u8,
    /// Parameters to start with instead of the defaults (name, value), applied
    /// in order as PARAM_SET would (e.g. a wrongly configured vehicle for a
    /// readiness test); empty by default.
    pub params: Vec<(String, f32)>,
    /// The autopilot the SITL presents itself as (ArduPilot by default).
    pub autopilot: AutopilotKind,
}

impl ServeConfig {
    /// Serve `world` on `link` in real time as system 1, unsigned, forever.
    pub fn new(world: World, link: LinkSpec) -> ServeConfig {
        ServeConfig {
            world,
            link,
            clock: Clock::Realtime { speedup: 1.0 },
            exit_on_outcome: false,
            signing_key: None,
            system_id: 1,
            params: Vec::new(),
            autopilot: AutopilotKind::ArduPilot,
        }
    }
}

/// What a serve run did (printed as one JSON line by the CLI).
#[derive(Debug, Clone, PartialEq)]
pub struct ServeSummary {
    /// The episode.
    pub report: EpisodeReport,
    /// The autopilot's counts.
    pub counters: Counters,
    /// Lockstep ticks taken on the timeout (0 in a deterministic run).
    pub lockstep_timeouts: u64,
    /// Tick messages that advanced the world.
    pub tick_messages: u64,
    /// Tick messages stamped with an earlier tick (not advancing).
    pub stale_tick_messages: u64,
    /// CRC-valid frames whose payload did not parse.
    pub parse_errors: u64,
    /// Of which unknown enum values.
    pub invalid_enum: u64,
    /// Frames sent.
    pub sent: u64,
    /// Frames not sent because no peer is known yet (udpin).
    pub unsent: u64,
    /// Sends that failed.
    pub send_errors: u64,
}

impl ServeSummary {
    /// One JSON object on one line (fixed decimals; deterministic for a
    /// deterministic run except the wall-time-driven counts `sent`/`unsent`).
    pub fn to_json_line(&self) -> String {
        let r = &self.report;
        format!(
            "{{\"outcome\":{},\"steps\":{},\"t_s\":{:.1},\"true_deviation_m\":{:.3},\
\"max_true_deviation_m\":{:.3},\"goal_distance_m\":{:.3},\"min_separation_m\":{:.3},\
\"source\":\"{}\",\"mode\":\"{}\",\"lockstep_timeouts\":{},\"tick_messages\":{},\
\"stale_tick_messages\":{},\"setpoints\":{},\"commands\":{},\"unsupported_commands\":{},\
\"parse_errors\":{},\"invalid_enum\":{},\"sent\":{},\"unsent\":{},\"send_errors\":{}}}",
            match r.ending(self.counters.setpoints) {
                super::Ending::Flying => "null".to_owned(),
                e => format!("\"{}\"", e.name()),
            },
            r.steps,
            r.t_s,
            r.true_deviation_m,
            r.max_true_deviation_m,
            r.goal_distance_m,
            r.min_separation_m,
            r.position_source(),
            r.autopilot.mode_name(r.mode),
            self.lockstep_timeouts,
            self.tick_messages,
            self.stale_tick_messages,
            self.counters.setpoints,
            self.counters.commands,
            self.counters.unsupported,
            self.parse_errors,
            self.invalid_enum,
            self.sent,
            self.unsent,
            self.send_errors,
        )
    }
}

/// Serve `config.world` over `config.link` until `shutdown` resolves, the
/// link fails, or (with `exit_on_outcome`) the world's outcome.
///
/// Must run inside a tokio runtime with the time and I/O drivers enabled (a
/// current-thread one is enough); the future is `Send` when `shutdown` is, so
/// it can be `tokio::spawn`ed next to a companion in the same process.
///
/// Shutdown: when `shutdown` resolves the loop returns at once; messages not
/// yet flushed in that iteration are dropped (nothing is in flight on the
/// SITL's side: it only answers), the receive task is aborted and awaited,
/// and the summary describes the world as it stands.
///
/// # Errors
/// [`ServeError::BadAddress`] / [`ServeError::Connect`] when the link cannot
/// be opened, [`ServeError::Link`] when a TCP or serial link fails,
/// [`ServeError::UnknownParam`] for a parameter the autopilot does not have.
pub async fn serve<F>(config: ServeConfig, shutdown: F) -> Result<ServeSummary, ServeError>
where
    F: Future<Output = ()>,
{
    if let Clock::Realtime { speedup } = config.clock
        && !(speedup.is_finite() && speedup > 0.0)
    {
        return Err(ServeError::BadSpeedup(speedup));
    }
    let mut ap = Autopilot::of_kind(config.autopilot, config.world, config.system_id, 1);
    for (name, value) in &config.params {
        if ap.set_param(name, *value).is_none() {
            return Err(ServeError::UnknownParam(name.clone()));
        }
    }
    let conn = Transport::open(config.link, config.signing_key).await?;
    let (tx, rx) = mpsc::channel(256);
    let reader = conn.spawn_receiver(tx);
    let mut run = Run {
        conn: &conn,
        system_id: config.system_id,
        ap,
        clock: config.clock,
        exit_on_outcome: config.exit_on_outcome,
        summary_counts: Counts::default(),
        out: Vec::with_capacity(32),
    };
    let result = run.run(rx, shutdown).await;
    reader.abort();
    // The aborted task finishes at its next await point: bounded.
    let _ = reader.await;
    result.map(|()| run.summary())
}

#[derive(Debug, Default, Clone, Copy)]
struct Counts {
    lockstep_timeouts: u64,
    tick_messages: u64,
    stale_tick_messages: u64,
    parse_errors: u64,
    invalid_enum: u64,
    sent: u64,
    unsent: u64,
    send_errors: u64,
}

struct Run<'a> {
    conn: &'a Transport,
    system_id: u8,
    ap: Autopilot,
    clock: Clock,
    exit_on_outcome: bool,
    summary_counts: Counts,
    out: Vec<MavMessage>,
}

impl Run<'_> {
    fn summary(&self) -> ServeSummary {
        let c = self.summary_counts;
        ServeSummary {
            report: self.ap.report(),
            counters: self.ap.counters(),
            lockstep_timeouts: c.lockstep_timeouts,
            tick_messages: c.tick_messages,
            stale_tick_messages: c.stale_tick_messages,
            parse_errors: c.parse_errors,
            invalid_enum: c.invalid_enum,
            sent: c.sent,
            unsent: c.unsent,
            send_errors: c.send_errors,
        }
    }

    async fn flush(&mut self) {
        let header = self.ap.header();
        for msg in self.out.drain(..) {
            match self.conn.send(&header, &msg).await {
                Ok(0) => self.summary_counts.unsent += 1,
                Ok(_) => self.summary_counts.sent += 1,
                Err(e) => {
                    self.summary_counts.send_errors += 1;
                    tracing::debug!("send {} failed: {e}", msg.message_name());
                }
            }
        }
    }

    fn step(&mut self) {
        let pe = self.summary_counts.parse_errors;
        let was_reported = self.ap.outcome_reported();
        self.ap.step(pe, &mut self.out);
        if !was_reported && let Some(o) = self.ap.world().outcome() {
            tracing::info!(
                outcome = o.name(),
                step = self.ap.world().observation().step,
                "world outcome"
            );
        }
    }

    async fn run<F>(
        &mut self,
        mut rx: mpsc::Receiver<Incoming>,
        shutdown: F,
    ) -> Result<(), ServeError>
    where
        F: Future<Output = ()>,
    {
        tokio::pin!(shutdown);
        let start = Instant::now();
        let mut heartbeat_due = start;
        let dt = Duration::from_secs_f64(self.ap.world().dt_s());
        let period = match &self.clock {
            Clock::Realtime { speedup } => dt.div_f64(*speedup),
            Clock::Lockstep { .. } => dt,
        };
        let mut next_tick = start + period;
        // Lockstep: when the wait for the current tick's message began
        // (None until a peer has been heard).
        let mut waiting_since: Option<Instant> = None;
        loop {
            let deadline = match &self.clock {
                Clock::Realtime { .. } => heartbeat_due.min(next_tick),
                Clock::Lockstep { timeout, .. } => match waiting_since {
                    Some(w) => heartbeat_due.min(w + *timeout),
                    None => heartbeat_due,
                },
            };
            tokio::select! {
                biased;
                () = &mut shutdown => return Ok(()),
                incoming = rx.recv() => match incoming {
                    Some(Incoming::Frame(header, msg)) => {
                        let pe = self.summary_counts.parse_errors;
                        self.ap.on_message(&header, &msg, pe, &mut self.out);
                        if let Clock::Lockstep { tick, .. } = &self.clock {
                            let me = self.ap.header();
                            let ours = header.system_id == me.system_id
                                && header.component_id == me.component_id;
                            if !ours {
                                if waiting_since.is_none() {
                                    waiting_since = Some(Instant::now());
                                }
                                if let Some(stamp) = tick.stamp(&msg, self.system_id) {
                                    if stamp != 0 && self.ap.is_earlier_tick_stamp(stamp) {
                                        self.summary_counts.stale_tick_messages += 1;
                                    } else {
                                        self.summary_counts.tick_messages += 1;
                                        self.step();
                                        waiting_since = Some(Instant::now());
                                    }
                                }
                            }
                        }
                    }
                    Some(Incoming::ParseError { invalid_enum }) => {
                        self.summary_counts.parse_errors += 1;
                        if invalid_enum {
                            self.summary_counts.invalid_enum += 1;
                        }
                    }
                    Some(Incoming::Failed(source)) => return Err(ServeError::Link { source }),
                    None => {
                        return Err(ServeError::Link {
                            source: io::Error::other("receive task ended"),
                        });
                    }
                },
                () = tokio::time::sleep_until(deadline) => {}
            }
            let now = Instant::now();
            if now >= heartbeat_due {
                self.out.push(self.ap.heartbeat());
                heartbeat_due += HEARTBEAT_PERIOD;
                if heartbeat_due <= now {
                    heartbeat_due = now + HEARTBEAT_PERIOD;
                }
            }
            match &self.clock {
                Clock::Realtime { .. } => {
                    let mut n = 0;
                    while now >= next_tick && n < MAX_CATCH_UP_TICKS {
                        if self.exit_on_outcome && self.ap.outcome_reported() {
                            break; // the episode ends at its outcome's tick
                        }
                        self.step();
                        next_tick += period;
                        n += 1;
                    }
                    if now >= next_tick {
                        next_tick = now + period;
                    }
                }
                Clock::Lockstep { timeout, .. } => {
                    if let Some(w) = waiting_since
                        && now >= w + *timeout
                    {
                        self.summary_counts.lockstep_timeouts += 1;
                        self.step();
                        waiting_since = Some(now);
                    }
                }
            }
            self.flush().await;
            if self.exit_on_outcome && self.ap.outcome_reported() {
                return Ok(());
            }
        }
    }
}
