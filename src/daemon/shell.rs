//! The daemon's tokio shell ([`run`]): owns the link, the 1 Hz timer and the
//! recording, and drives the synchronous [`Core`] with the shell's clock. The only
//! part of the daemon that knows tokio.
//!
//! # Shutdown
//! The shell stops on its shutdown future (Ctrl-C or SIGTERM in `driftguard
//! monitor`), on a fatal link error, or when the receiver ends. It then sends a last
//! STATUSTEXT and GNSS_INTEGRITY (unknown), each send bounded by [`SEND_TIMEOUT`]. A
//! command in flight is abandoned, not resent: the autopilot may or may not have
//! executed it (its ack would tell, and nobody is listening any more); the decision
//! log's `shutdown` line lists such commands so an operator can check the vehicle's
//! state.

use std::sync::Arc;
use std::time::Duration;

use super::core::{Brain, Core, DaemonError, quantise_us};
use crate::link::frame::Outbox;
use crate::link::tlog::TlogWriter;
use crate::link::transport::SigningDrops;
use crate::link::transport::{ErrorClass, Link, LinkError, RateLimit, Received};
use crate::link::vocab::Identity;
use crate::monitor::watchdog::LinkState;
use crate::time::MonitorUs;

/// Bound on each send of the shell (a serial port that does not drain).
pub const SEND_TIMEOUT: Duration = Duration::from_secs(1);
/// Period of our HEARTBEAT and GNSS_INTEGRITY (1 Hz).
pub const TIMER_PERIOD: Duration = Duration::from_secs(1);
/// Bound on stopping the receiver task at shutdown.
pub const STOP_TIMEOUT: Duration = Duration::from_secs(2);

/// The wall clock of the shell: µs since the UNIX epoch at start, advanced by a
/// monotonic clock (so it never goes backwards when the system time is stepped).
#[derive(Debug, Clone, Copy)]
pub struct ShellClock {
    base_unix_us: u64,
    start: tokio::time::Instant,
}

impl ShellClock {
    /// Start now.
    #[must_use]
    pub fn start() -> Self {
        let base_unix_us = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX));
        Self {
            base_unix_us,
            start: tokio::time::Instant::now(),
        }
    }

    /// The monitor's clock, quantised (see [`quantise_us`]).
    #[must_use]
    pub fn now_us(&self) -> MonitorUs {
        let elapsed = u64::try_from(self.start.elapsed().as_micros()).unwrap_or(u64::MAX);
        quantise_us(MonitorUs::from_us(self.base_unix_us).saturating_add(elapsed))
    }
}

/// Counts of the shell (what the link layer dropped before the core).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ShellStats {
    /// Frames received and handed to the core.
    pub received: u64,
    /// CRC-valid frames the parser rejected (unknown enum values, bad payloads).
    pub parse_errors: u64,
    /// Of those, unknown enum values.
    pub invalid_enum: u64,
    /// Other transient receive errors.
    pub transient: u64,
    /// Frames sent.
    pub sent: u64,
    /// Sends that failed (not sent, not recorded).
    pub send_failures: u64,
    /// Frames not sent because a `udpin` link has heard no peer yet (routine until
    /// the autopilot speaks: not a failure, said by the waiting line instead).
    pub unsent_no_peer: u64,
}

/// Why the shell stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The shutdown future completed.
    Shutdown,
    /// The receiver ended (fatal link error reported separately).
    ReceiverEnded,
}

/// What [`run`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunSummary {
    /// Why it stopped.
    pub stop: StopReason,
    /// Link-layer counts.
    pub shell: ShellStats,
}

/// Where the shell records (`--record`).
pub type Recorder = TlogWriter<Box<dyn std::io::Write + Send>>;

async fn send_all(
    link: &Link,
    identity: Option<Identity>,
    now_us: MonitorUs,
    out: &mut Outbox,
    recorder: &mut Option<Recorder>,
    stats: &mut ShellStats,
    limit: &mut RateLimit,
) -> Result<(), DaemonError> {
    let Some(identity) = identity else {
        out.clear();
        return Ok(());
    };
    let header = identity.header(0);
    for m in out.drain() {
        match tokio::time::timeout(SEND_TIMEOUT, link.send_as(header, &m)).await {
            Ok(Ok(sent)) => {
                stats.sent += 1;
                if let Some(r) = recorder.as_mut() {
                    r.write_frame(now_us.as_us(), &sent.frame)?;
                }
            }
            Ok(Err(e)) if e.class() == ErrorClass::Fatal => return Err(e.into()),
            Ok(Err(LinkError::NothingSent)) => stats.unsent_no_peer += 1,
            Ok(Err(e)) => {
                stats.send_failures += 1;
                if let Some(n) = limit.admit(now_us.as_us()) {
                    tracing::warn!(%e, suppressed = n, "send failed");
                }
            }
            Err(_) => {
                stats.send_failures += 1;
                if let Some(n) = limit.admit(now_us.as_us()) {
                    tracing::warn!(suppressed = n, "send timed out");
                }
            }
        }
    }
    if let Some(r) = recorder.as_mut() {
        r.flush()?;
    }
    Ok(())
}

/// Run the shell over `link` until `shutdown` completes or the link fails for good.
///
/// One task receives (bounded by the link's receive timeout) and forwards frames over
/// a channel; this loop owns the core and does every send, so frames are processed
/// and recorded in one order. A select over the shutdown future, the 1 Hz timer and
/// the channel; every wait is bounded.
///
/// # Errors
/// [`DaemonError::Link`] on a fatal link error, [`DaemonError::DecisionLog`] /
/// [`DaemonError::Record`] when the logs cannot be written. The core is finished
/// (its `shutdown` line written) in every case but a decision-log failure.
pub async fn run<B: Brain>(
    link: Arc<Link>,
    core: &mut Core<B>,
    mut recorder: Option<Recorder>,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<RunSummary, DaemonError> {
    let clock = ShellClock::start();
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Result<Received, LinkError>>(256);
    let receiver = {
        let link = Arc::clone(&link);
        tokio::spawn(async move {
            loop {
                let r = link.recv().await;
                let fatal = matches!(&r, Err(e) if e.class() == ErrorClass::Fatal);
                let silent = matches!(&r, Err(e) if e.class() == ErrorClass::Silent);
                if !silent && tx.send(r).await.is_err() {
                    break;
                }
                if fatal {
                    break;
                }
            }
        })
    };
    let mut stats = ShellStats::default();
    let mut limit = RateLimit::new(5_000_000);
    let mut waiting = WaitingReport::new(clock.now_us());
    let mut out = Outbox::with_capacity(16);
    let mut timer = tokio::time::interval(TIMER_PERIOD);
    timer.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    tokio::pin!(shutdown);
    let result: Result<StopReason, DaemonError> = loop {
        tokio::select! {
            biased;
            () = &mut shutdown => break Ok(StopReason::Shutdown),
            r = rx.recv() => match r {
                None => break Ok(StopReason::ReceiverEnded),
                Some(Ok(frame)) => {
                    let now_us = clock.now_us();
                    stats.received += 1;
                    if let Some(r) = recorder.as_mut()
                        && let Err(e) = r.write_frame(now_us.as_us(), &frame.frame)
                    {
                        break Err(e.into());
                    }
                    if let Err(e) = core.on_frame(now_us, &frame, &mut out) {
                        break Err(e);
                    }
                    if let Err(e) = send_all(&link, core.identity(), now_us, &mut out, &mut recorder, &mut stats, &mut limit).await {
                        break Err(e);
                    }
                }
                Some(Err(e)) => match e.class() {
                    ErrorClass::Fatal => break Err(e.into()),
                    _ => {
                        if let LinkError::Parse { invalid_enum, .. } = &e {
                            stats.parse_errors += 1;
                            stats.invalid_enum += u64::from(*invalid_enum);
                        } else {
                            stats.transient += 1;
                        }
                        if let Some(n) = limit.admit(clock.now_us().as_us()) {
                            tracing::warn!(%e, suppressed = n, "frame skipped");
                        }
                    }
                },
            },
            _ = timer.tick() => {
                let now_us = clock.now_us();
                waiting.on_timer(now_us, core.link_state(), &link);
                if let Err(e) = core.on_timer(now_us, &mut out) {
                    break Err(e);
                }
                if let Err(e) = send_all(&link, core.identity(), now_us, &mut out, &mut recorder, &mut stats, &mut limit).await {
                    break Err(e);
                }
            }
        }
    };
    // Designed shutdown: a last word to the GCS (bounded sends), then the receiver.
    if !matches!(result, Err(DaemonError::Link(_))) {
        let now_us = clock.now_us();
        if core.on_shutdown(now_us, &mut out).is_ok() {
            let _ = send_all(
                &link,
                core.identity(),
                now_us,
                &mut out,
                &mut recorder,
                &mut stats,
                &mut limit,
            )
            .await;
        }
    }
    receiver.abort();
    let _ = tokio::time::timeout(STOP_TIMEOUT, receiver).await;
    let finished = core.finish();
    if let Some(mut r) = recorder {
        r.flush()?;
    }
    let stop = result?;
    finished?;
    Ok(RunSummary { stop, shell: stats })
}

/// The first "waiting for the autopilot" line comes after this long without one, s.
pub const WAITING_FIRST_S: u64 = 5;
/// The waiting line repeats with a gap that doubles up to this, s.
pub const WAITING_MAX_GAP_S: u64 = 60;
/// Waiting longer than this is a warning (someone must check the address, the cable
/// or the autopilot's output), s; before, an info line.
pub const WAITING_WARN_AFTER_S: u64 = 30;
/// At most one line about frames dropped by signing per this long, µs.
pub const SIGNING_DROPS_EVERY_US: u64 = 30_000_000;

/// What the shell says while no autopilot HEARTBEAT has been heard, and about frames
/// that signing drops (time is an argument).
///
/// Until the first heartbeat: one line after [`WAITING_FIRST_S`], then again with a
/// gap that doubles up to [`WAITING_MAX_GAP_S`] ("waiting for the autopilot's
/// HEARTBEAT on ADDR (N s)", with what the link sees: nothing, or frames that
/// signing dropped), at info up to [`WAITING_WARN_AFTER_S`] and at warn after (at
/// once when signing dropped frames: a key mismatch). Once
/// connected: new signing drops at most once per [`SIGNING_DROPS_EVERY_US`], at warn
/// (a key mismatch or a stranger on the link).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WaitingReport {
    start_us: MonitorUs,
    next_s: u64,
    gap_s: u64,
    said_drops: SigningDrops,
    drops_said_us: Option<MonitorUs>,
}

/// One line of [`WaitingReport`]: its level and its text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WaitingLine {
    /// A warning (else info).
    pub warn: bool,
    /// The text.
    pub text: String,
}

impl WaitingReport {
    /// Waiting since `start_us`.
    #[must_use]
    pub fn new(start_us: MonitorUs) -> Self {
        Self {
            start_us,
            next_s: WAITING_FIRST_S,
            gap_s: WAITING_FIRST_S * 2,
            said_drops: SigningDrops::default(),
            drops_said_us: None,
        }
    }

    /// The timer at `now_us`: the line due, if any. `address` is the connection
    /// string, `outbound` whether we send to a fixed peer (`udpout`, `tcpout`,
    /// serial), `drops` the link's signing drops (`None`: no key, or not counted).
    pub fn line(
        &mut self,
        now_us: MonitorUs,
        state: LinkState,
        address: &str,
        outbound: bool,
        drops: Option<SigningDrops>,
    ) -> Option<WaitingLine> {
        let waited_s = now_us.saturating_sub(self.start_us) / 1_000_000;
        let drops_text = drops.and_then(|d| self.new_drops(d));
        if state != LinkState::Waiting {
            let text = drops_text?;
            if self
                .drops_said_us
                .is_some_and(|t| now_us.saturating_sub(t) < SIGNING_DROPS_EVERY_US)
            {
                return None;
            }
            self.drops_said_us = Some(now_us);
            self.said_drops = drops.unwrap_or_default();
            return Some(WaitingLine {
                warn: true,
                text: format!("frames dropped by signing on {address}: {text}"),
            });
        }
        if waited_s < self.next_s {
            return None;
        }
        self.next_s = waited_s + self.gap_s;
        self.gap_s = (self.gap_s * 2).min(WAITING_MAX_GAP_S);
        let drops_text_said = drops_text.is_some();
        let seen = match (drops_text, outbound) {
            (Some(t), _) => {
                self.said_drops = drops.unwrap_or_default();
                self.drops_said_us = Some(now_us);
                t
            }
            (None, true) => "sending our HEARTBEAT there, nothing heard back".to_owned(),
            (None, false) => "nothing heard: is the autopilot sending to this address?".to_owned(),
        };
        Some(WaitingLine {
            // Frames dropped by signing are a key mismatch someone must fix: a
            // warning at once.
            warn: waited_s > WAITING_WARN_AFTER_S || drops_text_said,
            text: format!(
                "waiting for the autopilot's HEARTBEAT on {address} ({waited_s} s): {seen}"
            ),
        })
    }

    /// The drops since the last line that named them, as words (`None`: none new).
    fn new_drops(&self, d: SigningDrops) -> Option<String> {
        let (u, b, r) = (
            d.unsigned - self.said_drops.unsigned.min(d.unsigned),
            d.bad_signature - self.said_drops.bad_signature.min(d.bad_signature),
            d.replayed - self.said_drops.replayed.min(d.replayed),
        );
        if u + b + r == 0 {
            return None;
        }
        let mut parts = Vec::new();
        if u > 0 {
            parts.push(format!(
                "{u} unsigned frames dropped (this link requires signing: is the sender signing?)"
            ));
        }
        if b > 0 {
            parts.push(format!(
                "{b} frames with a bad signature dropped (another key, or an old timestamp)"
            ));
        }
        if r > 0 {
            parts.push(format!("{r} replayed signed frames dropped"));
        }
        Some(parts.join("; "))
    }

    /// [`WaitingReport::line`] for `link`, logged.
    fn on_timer(&mut self, now_us: MonitorUs, state: LinkState, link: &Link) {
        let address = link.address();
        let outbound = !(address.starts_with("udpin:")
            || address.starts_with("tcpin:")
            || address.starts_with("udp socket"));
        if let Some(l) = self.line(now_us, state, address, outbound, link.signing_drops()) {
            if l.warn {
                tracing::warn!("{}", l.text);
            } else {
                tracing::info!("{}", l.text);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(us: u64) -> MonitorUs {
        MonitorUs::from_us(us)
    }

    const S: u64 = 1_000_000;

    fn lines(r: &mut WaitingReport, until_s: u64, state: LinkState) -> Vec<(u64, WaitingLine)> {
        (0..=until_s)
            .filter_map(|t| {
                r.line(m(t * S), state, "udpin:0.0.0.0:14550", false, None)
                    .map(|l| (t, l))
            })
            .collect()
    }

    #[test]
    fn waiting_is_said_after_five_seconds_then_less_often_and_warned_after_thirty() {
        let mut r = WaitingReport::new(m(0));
        let said = lines(&mut r, 200, LinkState::Waiting);
        let at: Vec<u64> = said.iter().map(|(t, _)| *t).collect();
        assert_eq!(at, vec![5, 15, 35, 75, 135, 195]);
        assert_eq!(
            said[0].1.text,
            "waiting for the autopilot's HEARTBEAT on udpin:0.0.0.0:14550 (5 s): nothing heard: is the autopilot sending to this address?"
        );
        assert!(!said[0].1.warn && !said[1].1.warn);
        assert!(said[2].1.warn, "35 s without a heartbeat needs a person");
    }

    #[test]
    fn nothing_is_said_once_connected_and_udpout_says_it_sends() {
        let mut r = WaitingReport::new(m(0));
        assert!(lines(&mut r, 100, LinkState::Connected).is_empty());
        let mut r = WaitingReport::new(m(0));
        let l = r
            .line(
                m(6 * S),
                LinkState::Waiting,
                "udpout:127.0.0.1:14551",
                true,
                None,
            )
            .map(|l| l.text);
        assert_eq!(
            l.as_deref(),
            Some(
                "waiting for the autopilot's HEARTBEAT on udpout:127.0.0.1:14551 (6 s): sending our HEARTBEAT there, nothing heard back"
            )
        );
    }

    #[test]
    fn signing_drops_are_warned_while_waiting_and_once_connected() {
        let mut r = WaitingReport::new(m(0));
        let d = SigningDrops {
            unsigned: 12,
            ..SigningDrops::default()
        };
        let l = r
            .line(
                m(5 * S),
                LinkState::Waiting,
                "udpin:0.0.0.0:14550",
                false,
                Some(d),
            )
            .filter(|l| l.warn)
            .map(|l| l.text)
            .unwrap_or_default();
        assert!(l.ends_with("(5 s): 12 unsigned frames dropped (this link requires signing: is the sender signing?)"), "{l}");
        // Connected, nothing new: silent; new bad signatures: one warning, then
        // nothing for 30 s.
        assert_eq!(
            r.line(m(6 * S), LinkState::Connected, "a", false, Some(d)),
            None
        );
        let d2 = SigningDrops {
            bad_signature: 3,
            ..d
        };
        assert_eq!(
            r.line(m(7 * S), LinkState::Connected, "a", false, Some(d2)),
            None,
            "within 30 s of the last"
        );
        let l = r.line(m(40 * S), LinkState::Connected, "a", false, Some(d2));
        assert!(
            l.as_ref()
                .is_some_and(|l| l.warn && l.text.contains("3 frames with a bad signature")),
            "{l:?}"
        );
        assert_eq!(
            r.line(m(80 * S), LinkState::Connected, "a", false, Some(d2)),
            None
        );
    }
}
