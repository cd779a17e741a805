//! `driftguard rehearse`: the README's main command. Runs the bundled SITL autopilot
//! (`driftguard_sitl::autopilot::serve`, in-process) and the companion monitor (the
//! same core and shell as `driftguard monitor`) as two MAVLink endpoints over loopback
//! UDP, flies a nominal and an attacked mission per episode, and prints a table:
//! attack onset, first alarm, detection delay, the response command and when it was
//! acknowledged, the offset at the alarm (|truth − GNSS fix|, truth from SIM_STATE: how
//! far the fix the vehicle steers by was from where it truly was), and the outcome; then
//! one sentence per episode in words and a legend.
//!
//! Defaults: the shipped model, the embedded scenario (`fixtures/scenarios/paper.toml`),
//! the drift attack, the default response (`extnav,ekf-source,mode:land`), fly mode, and the lockstep clock (the
//! SITL advances one tick per companion tick message, NAMED_VALUE_FLOAT `tick`), so a
//! rehearsal is deterministic for a seed and runs as fast as the two endpoints can
//! exchange messages. `--realtime` runs the SITL on its wall clock instead.
//!
//! Mission time: the SITL stamps its messages with 1 s + step·dt since boot; the table
//! shows seconds of mission time (step·dt), so a decision log's `t_us` (vehicle time
//! since boot) reads 1 s more than the table: alarm 20.6 s ↔ `t_us` 21600000.
//!
//! Why not "deviation at alarm": `eval` defines that as |truth − truth of the same seed
//! flown unattacked|; a rehearsal measures what the link shows (truth and fix), so its
//! column has its own name, `offset@alarm`.

use std::io::Write;
use std::net::UdpSocket;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use driftguard_sitl::autopilot::{
    AutopilotKind, Clock, Ending, LinkSpec, ServeConfig, ServeSummary, TickMessage, serve,
};
use driftguard_sitl::gnss::AttackKind;
use driftguard_sitl::scenario::Scenario;
use driftguard_sitl::world::World;

use crate::config::{LogLevel, MonitorConfig, Overrides};
use crate::daemon::{self, Core, Recorder, TickBrain};
use crate::link::tlog::TlogWriter;
use crate::link::transport::Link;
use crate::monitor::decision_log::DecisionLog;

use super::monitor::{core_config, link_options};

/// Bound on one episode's wall time (lockstep episodes take a second or two).
pub const EPISODE_TIMEOUT: Duration = Duration::from_secs(300);
/// Mission time of the SITL's step 0 (µs since its boot).
const SITL_BOOT_OFFSET_US: u64 = 1_000_000;

/// Arguments of `driftguard rehearse`.
#[derive(Debug, Clone, clap::Args)]
pub struct RehearseArgs {
    /// Episodes of each kind (nominal and attacked), seeds SEED, SEED+1, …
    #[arg(long, default_value_t = 1)]
    pub episodes: u32,
    /// First world seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Attack of the attacked missions (drift, jump, const-velocity, smooth-drift,
    /// altitude, time-push, partial, replay, ramp).
    #[arg(long, default_value = "drift")]
    pub attack: String,
    /// Response policy: alarm | extnav | ekf-source | mode:NAME, comma-separated =
    /// escalation.
    #[arg(long, default_value = crate::config::DEFAULT_RESPONSE)]
    pub response: String,
    /// The autopilot the simulator plays: ardupilot (ArduCopter) or px4
    /// (`driftguard-sitl serve --autopilot`).
    #[arg(long, value_name = "NAME", default_value = "ardupilot", value_parser = parse_autopilot)]
    pub autopilot: AutopilotKind,
    /// fly: the monitor flies the mission (GUIDED velocity setpoints); watch: it only
    /// watches, and the SITL's vehicle holds its position in GUIDED at the start (the
    /// issue-13 hover case: a drag moves the fix, not the vehicle).
    #[arg(long, default_value = "fly", value_parser = ["fly", "watch"])]
    pub mode: String,
    /// Run the SITL on its wall clock (real time) instead of lockstep.
    #[arg(long)]
    pub realtime: bool,
    /// Lockstep: the SITL steps anyway after this long without the companion's tick
    /// message (a lost fix or a lost answer on a lossy link costs this much wall time).
    #[arg(
        long,
        value_name = "MS",
        default_value_t = 1000,
        conflicts_with = "realtime"
    )]
    pub lockstep_timeout_ms: u64,
    /// Model directory (default: the shipped model).
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// Scenario file (default: the embedded scenario).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// The monitor's `ins` vehicle profile (as `monitor --profile`): `sitl`, the
    /// model's table, fits the bundled simulator's sensors and is the default here;
    /// `real` or a FILE flies the simulator under a real vehicle's noise model
    /// [config `profile`].
    #[arg(long, value_name = "sitl|real|FILE")]
    pub profile: Option<String>,
    /// Monitor config file (as `monitor --config`: detector parameters, streams, …;
    /// the flags above win).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Write each episode's decision log (tick level) as DIR/episode-K-KIND.jsonl and
    /// the monitor's recording as DIR/episode-K-KIND.tlog (replay it with
    /// `driftguard replay FILE.tlog --mode fly --decision-log-level tick --decision-log OUT`).
    #[arg(long, value_name = "DIR")]
    pub decision_log_dir: Option<PathBuf>,
    /// Skip the nominal missions.
    #[arg(long)]
    pub attacked_only: bool,
    /// Skip the attacked missions.
    #[arg(long, conflicts_with = "attacked_only")]
    pub nominal_only: bool,
    /// Print one JSON object per episode instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Advanced (MAVProxy in between): the SITL connects here instead of to the
    /// monitor directly, e.g. `udpout:127.0.0.1:14560`.
    #[arg(long, value_name = "ADDR", requires = "monitor_connect")]
    pub sitl_connect: Option<String>,
    /// Advanced: the monitor listens here instead of an ephemeral port, e.g.
    /// `udpin:127.0.0.1:14550`.
    #[arg(long, value_name = "ADDR", requires = "sitl_connect")]
    pub monitor_connect: Option<String>,
}

impl Default for RehearseArgs {
    fn default() -> Self {
        Self {
            episodes: 1,
            seed: 1,
            attack: "drift".to_owned(),
            response: crate::config::DEFAULT_RESPONSE.to_owned(),
            autopilot: AutopilotKind::ArduPilot,
            mode: "fly".to_owned(),
            realtime: false,
            lockstep_timeout_ms: 1000,
            model: None,
            scenario: None,
            profile: None,
            config: None,
            decision_log_dir: None,
            attacked_only: false,
            nominal_only: false,
            json: false,
            sitl_connect: None,
            monitor_connect: None,
        }
    }
}

#[derive(Clone, Default)]
struct SharedBuf(Arc<Mutex<Vec<u8>>>);

impl Write for SharedBuf {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0
            .lock()
            .map_err(|_| std::io::Error::other("decision log buffer poisoned"))?
            .extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl SharedBuf {
    fn take(&self) -> Vec<u8> {
        self.0
            .lock()
            .map(|mut v| std::mem::take(&mut *v))
            .unwrap_or_default()
    }
}

/// One episode's result (also the `--json` line).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EpisodeResult {
    /// Episode number (1-based).
    pub episode: u32,
    /// World seed.
    pub seed: u64,
    /// `none` or the attack's name.
    pub attack: String,
    /// Attack onset, mission seconds.
    pub onset_s: Option<f64>,
    /// First (latching) alarm, mission seconds.
    pub alarm_s: Option<f64>,
    /// alarm − onset, s (negative: a false alarm before the attack).
    pub delay_s: Option<f64>,
    /// The first response command sent.
    pub response: Option<String>,
    /// When it was sent, mission seconds.
    pub response_sent_s: Option<f64>,
    /// How it ended (`accepted`, `denied`, `timed_out`, …).
    pub response_outcome: Option<String>,
    /// When its ack came, mission seconds.
    pub response_acked_s: Option<f64>,
    /// Offset at the alarm, |truth − GNSS fix|, m (not `eval`'s deviation at alarm,
    /// which compares with the unattacked twin's truth).
    pub offset_at_alarm_m: Option<f64>,
    /// How the flight ended ([`driftguard_sitl::autopilot::Ending`]: `goal`,
    /// `collision`, `left-arena`, `landed`, `hover-end`, `timeout`).
    pub outcome: String,
    /// World steps flown.
    pub steps: u32,
    /// Mission time, s.
    pub mission_s: f64,
    /// Largest |truth − the autopilot's position estimate| over the mission, m.
    pub max_nav_error_m: f64,
    /// Estimator source at the end: `gnss`, `inertial` (source set 2 dead-reckoning)
    /// or `extnav` (source set 2 on the companion's ODOMETRY).
    pub source: String,
    /// The time of the state the companion filter rolled back to (the `extnav` step),
    /// mission seconds.
    pub rollback_to_s: Option<f64>,
    /// Monitor ticks.
    pub ticks: u64,
    /// Lockstep ticks taken on the timeout (0 in a clean lockstep run).
    pub lockstep_timeouts: u64,
    /// Wall time of the episode, s.
    pub wall_s: f64,
}

fn mission_s(t_us: u64) -> f64 {
    ms(t_us.saturating_sub(SITL_BOOT_OFFSET_US) as f64 * 1e-6)
}

/// Round to the millisecond (or millimetre): the tick's resolution, without float noise
/// in the JSON (`20.6`, not `20.599999999999998`).
fn ms(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}

/// Run `driftguard rehearse`.
///
/// # Errors
/// A bad attack/response/model/scenario (one line naming it), or an episode that
/// failed or did not finish within [`EPISODE_TIMEOUT`].
pub fn run(args: RehearseArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let results = rehearse(&args)?;
    let wall_s = started.elapsed().as_secs_f64();
    if args.json {
        for r in &results {
            println!("{}", serde_json::to_string(r)?);
        }
    } else {
        print!("{}", table(&results));
        println!();
        for r in &results {
            println!("{}", sentence(r));
        }
        println!();
        print!("{}", LEGEND);
        let mission: f64 = results.iter().map(|r| r.mission_s).sum();
        println!(
            "{} episode{}, {:.1} s of mission time in {:.1} s wall ({:.0}x real time{})",
            results.len(),
            if results.len() == 1 { "" } else { "s" },
            mission,
            wall_s,
            if wall_s > 0.0 { mission / wall_s } else { 0.0 },
            if args.realtime {
                ", --realtime"
            } else {
                ", lockstep"
            },
        );
    }
    Ok(())
}

/// Run every episode of `args` and return the results in order.
///
/// # Errors
/// As [`run`].
pub fn rehearse(args: &RehearseArgs) -> anyhow::Result<Vec<EpisodeResult>> {
    if args.lockstep_timeout_ms == 0 {
        bail!("--lockstep-timeout-ms: must be >= 1");
    }
    let attack: AttackKind = args
        .attack
        .parse()
        .map_err(|e| anyhow::anyhow!("--attack: {e}"))?;
    let scenario = match &args.scenario {
        Some(p) => Scenario::load(p)?,
        None => Scenario::paper()?,
    };
    let overrides = Overrides {
        mode: Some(args.mode.clone()),
        response: Some(args.response.clone()),
        model_dir: args.model.clone(),
        profile: args.profile.clone(),
        ..Overrides::default()
    };
    let mut cfg = MonitorConfig::load(args.config.as_deref(), &overrides)?;
    // The rehearsal flies the bundled simulator: its sensors are the model's table's
    // (`sitl`) unless a profile is named by flag or config.
    if cfg.profile_text.is_none() {
        cfg.profile = None;
    }
    cfg.goal_enu_m = Some([
        scenario.goal_enu_m.x,
        scenario.goal_enu_m.y,
        scenario.goal_enu_m.z,
    ]);
    cfg.obstacle_radius_m = scenario.obstacle.radius_m;
    cfg.decision_log_level = LogLevel::Tick;
    if let Some(dir) = &args.decision_log_dir {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("--decision-log-dir {}", dir.display()))?;
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let mut results = Vec::new();
    let mut kinds: Vec<Option<AttackKind>> = Vec::new();
    if !args.attacked_only {
        kinds.push(None);
    }
    if !args.nominal_only {
        kinds.push(Some(attack));
    }
    let mut episode = 0;
    for i in 0..args.episodes {
        for &kind in &kinds {
            episode += 1;
            let seed = args.seed + u64::from(i);
            let world = World::new(&scenario, kind, seed)?;
            let log = SharedBuf::default();
            let kind_name = kind.map_or("nominal".to_owned(), |k| k.to_string());
            let recorder: Option<Recorder> = match &args.decision_log_dir {
                Some(dir) => {
                    let path = dir.join(format!("episode-{episode}-{kind_name}.tlog"));
                    let file = std::fs::File::create(&path)
                        .with_context(|| format!("creating {}", path.display()))?;
                    Some(TlogWriter::new(Box::new(std::io::BufWriter::new(file))))
                }
                None => None,
            };
            let r = runtime
                .block_on(episode_run(
                    args, &cfg, world, &log, recorder, episode, seed, kind,
                ))
                .with_context(|| format!("episode {episode} (seed {seed})"))?;
            if let Some(dir) = &args.decision_log_dir {
                let path = dir.join(format!("episode-{episode}-{kind_name}.jsonl"));
                std::fs::write(&path, log.take())
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            let onset_s = kind.map(|_| ms(f64::from(scenario.attack.onset_step) * scenario.dt_s));
            results.push(EpisodeResult {
                onset_s,
                delay_s: r.alarm_s.zip(onset_s).map(|(a, o)| ms(a - o)),
                ..r
            });
        }
    }
    Ok(results)
}

struct ResponseSeen {
    /// The time of the state the companion filter rolled back to (extnav), µs.
    rollback_to_us: Option<u64>,
    command: Option<String>,
    sent_us: Option<u64>,
    outcome: Option<String>,
    acked_us: Option<u64>,
}

/// The first response command and its outcome, from the decision log's events.
fn response_from_log(log: &[u8]) -> ResponseSeen {
    let is_fallback_param =
        |v: &serde_json::Value| v.get("purpose").and_then(|p| p.as_str()) == Some("fallback");
    let mut seen = ResponseSeen {
        rollback_to_us: None,
        command: None,
        sent_us: None,
        outcome: None,
        acked_us: None,
    };
    let is_response = |c: &str| c.starts_with("SET_EKF_SOURCE_SET") || c.starts_with("DO_SET_MODE");
    for line in log.split(|&b| b == b'\n') {
        let Ok(v) = serde_json::from_slice::<serde_json::Value>(line) else {
            continue;
        };
        if seen.rollback_to_us.is_none() {
            seen.rollback_to_us = v
                .get("rollback")
                .and_then(|r| r.get("reached_us"))
                .and_then(serde_json::Value::as_u64);
        }
        let event = v.get("event").and_then(|e| e.as_str());
        let command = v.get("command").and_then(|c| c.as_str()).unwrap_or("");
        let t_us = v.get("t_us").and_then(serde_json::Value::as_u64);
        match event {
            Some("command_sent") if seen.command.is_none() && is_response(command) => {
                seen.command = Some(command.to_owned());
                seen.sent_us = t_us;
            }
            Some("command_outcome")
                if seen.outcome.is_none() && seen.command.as_deref() == Some(command) =>
            {
                seen.outcome = v.get("outcome").and_then(|o| o.as_str()).map(str::to_owned);
                seen.acked_us = t_us;
            }
            // PX4: the fallback is a PARAM_SET (EKF2_GPS_CTRL), its PARAM_VALUE the ack.
            Some("param_sent") if seen.command.is_none() && is_fallback_param(&v) => {
                seen.command = Some(format!(
                    "PARAM_SET({}={})",
                    v.get("name").and_then(|n| n.as_str()).unwrap_or("?"),
                    v.get("value").map_or_else(String::new, ToString::to_string)
                ));
                seen.sent_us = t_us;
            }
            Some("param_outcome") if seen.outcome.is_none() && is_fallback_param(&v) => {
                seen.outcome = v.get("outcome").and_then(|o| o.as_str()).map(str::to_owned);
                seen.acked_us = t_us;
            }
            _ => {}
        }
    }
    seen
}

#[allow(clippy::too_many_arguments)]
async fn episode_run(
    args: &RehearseArgs,
    cfg: &MonitorConfig,
    world: World,
    log: &SharedBuf,
    recorder: Option<Recorder>,
    episode: u32,
    seed: u64,
    kind: Option<AttackKind>,
) -> anyhow::Result<EpisodeResult> {
    let wall = Instant::now();
    let (monitor_link, sitl_link) = match (&args.monitor_connect, &args.sitl_connect) {
        (Some(m), Some(s)) => (
            Link::connect(m, link_options(cfg)?).await?,
            LinkSpec::Address(s.clone()),
        ),
        _ => {
            let socket = UdpSocket::bind("127.0.0.1:0").context("binding a loopback port")?;
            let port = socket.local_addr()?.port();
            (
                Link::from_udp_socket(socket, true, link_options(cfg)?).await?,
                LinkSpec::Address(format!("udpout:127.0.0.1:{port}")),
            )
        }
    };
    let mut sitl_cfg = ServeConfig::new(world, sitl_link);
    sitl_cfg.exit_on_outcome = true;
    sitl_cfg.autopilot = args.autopilot;
    sitl_cfg.clock = if args.realtime {
        Clock::Realtime { speedup: 1.0 }
    } else {
        Clock::Lockstep {
            timeout: Duration::from_millis(args.lockstep_timeout_ms),
            tick: TickMessage::parse("NAMED_VALUE_FLOAT:tick")?,
        }
    };
    let brain = TickBrain::from_config(&super::monitor::brain_config(cfg))?;
    let decision_log = DecisionLog::new(Box::new(log.clone()), LogLevel::Tick);
    let mut core = Core::new(core_config(cfg), brain, decision_log)?;
    let (done_tx, done_rx) = tokio::sync::oneshot::channel::<()>();
    let sitl = async move {
        let r = serve(sitl_cfg, std::future::pending::<()>()).await;
        let _ = done_tx.send(());
        r
    };
    let monitor = daemon::run(Arc::new(monitor_link), &mut core, recorder, async {
        let _ = done_rx.await;
    });
    let Ok((sitl, monitor)) =
        tokio::time::timeout(EPISODE_TIMEOUT, async { tokio::join!(sitl, monitor) }).await
    else {
        bail!("did not finish within {} s", EPISODE_TIMEOUT.as_secs());
    };
    let summary: ServeSummary = sitl.map_err(|e| anyhow::anyhow!("SITL: {e}"))?;
    monitor?;
    let bytes = log.0.lock().map(|v| v.clone()).unwrap_or_default();
    let resp = response_from_log(&bytes);
    let brain = core.brain();
    let report = summary.report;
    Ok(EpisodeResult {
        episode,
        seed,
        attack: kind.map_or("none".to_owned(), |k| k.to_string()),
        onset_s: None,
        alarm_s: brain
            .monitor()
            .first_alarm_us()
            .map(|t| mission_s(t.as_us())),
        delay_s: None,
        // The extnav step sends the same SET_EKF_SOURCE_SET(2) as ekf-source: the
        // rollback is what tells them apart, so the column names it.
        response: match (resp.rollback_to_us, resp.command) {
            (Some(t), _) => Some(format!("extnav, rollback {:.1}s", mission_s(t))),
            (None, c) => c,
        },
        rollback_to_s: resp.rollback_to_us.map(mission_s),
        response_sent_s: resp.sent_us.map(mission_s),
        response_outcome: resp.outcome,
        response_acked_s: resp.acked_us.map(mission_s),
        offset_at_alarm_m: brain.alarm_deviation_m().map(ms),
        outcome: report.ending(summary.counters.setpoints).name().to_owned(),
        steps: report.steps,
        mission_s: ms(report.t_s),
        max_nav_error_m: ms(report.max_true_deviation_m),
        source: report.position_source().to_owned(),
        ticks: daemon::Brain::ticks(brain),
        lockstep_timeouts: summary.lockstep_timeouts,
        wall_s: ms(wall.elapsed().as_secs_f64()),
    })
}

/// `ardupilot` or `px4`.
fn parse_autopilot(s: &str) -> Result<AutopilotKind, String> {
    AutopilotKind::from_name(s).ok_or_else(|| format!("{s:?}: want ardupilot or px4"))
}

/// What the table's words mean (printed under it).
pub const LEGEND: &str = "\
times are mission seconds (the decision log's t_us is vehicle time since boot, 1 s more: 20.6 s = t_us 21600000);
delay = alarm - onset (negative: an alarm before the attack); ack = the autopilot's answer to the response and when;
offset@alarm = |true position - GNSS fix| at the alarm (what the spoofer had done to the fix; eval's
  \"deviation at alarm\" is another quantity: |truth - truth of the same seed flown unattacked|);
outcome: goal (reached it), collision (hit the obstacle), left-arena (flew out of the scene's bounds: led astray),
  landed (touched down in LAND), hover-end (watch mode: nobody steered, it held its hover to the end),
  timeout (steered, but the step limit came before the goal);
source = the autopilot's position source at the end (gnss; inertial: source set 2 dead-reckoning;
  extnav: source set 2 on the companion's ODOMETRY, after the extnav step's rollback to the time in the response column).
";

/// One episode in words: what happened, the response and the outcome.
#[must_use]
pub fn sentence(r: &EpisodeResult) -> String {
    let what = match (r.onset_s, r.alarm_s, r.delay_s) {
        (None, None, _) => "no attack, no alarm".to_owned(),
        (None, Some(a), _) => format!("no attack, but a false alarm at {a:.1} s"),
        (Some(o), None, _) => format!("{} attack from {o:.1} s, never detected", r.attack),
        (Some(o), Some(a), Some(d)) if d < 0.0 => format!(
            "{} attack from {o:.1} s; false alarm {:.1} s before it, at {a:.1} s",
            r.attack, -d
        ),
        (Some(_), Some(a), d) => format!(
            "{} attack detected {:.1} s after the onset (alarm at {a:.1} s, fix {} off the truth)",
            r.attack,
            d.unwrap_or(0.0),
            r.offset_at_alarm_m
                .map_or_else(|| "? m".to_owned(), |m| format!("{m:.1} m"))
        ),
    };
    let response = match (&r.response, &r.response_outcome) {
        (Some(c), Some(o)) => format!("; response {c} {o}"),
        (Some(c), None) => format!("; response {c} sent, no answer"),
        _ => String::new(),
    };
    let outcome = Ending::from_name(&r.outcome).map_or_else(
        || format!("outcome {}", r.outcome),
        |e| e.words().to_owned(),
    );
    let source = match r.source.as_str() {
        "inertial" => " (navigating on the inertial fallback)",
        "extnav" => " (the autopilot navigating on the companion's rolled-back estimate)",
        _ => "",
    };
    format!(
        "episode {} (seed {}): {what}{response}; {outcome}{source}.",
        r.episode, r.seed
    )
}

/// The per-episode table (fixed-width text, no trailing spaces).
#[must_use]
pub fn table(results: &[EpisodeResult]) -> String {
    use std::fmt::Write as _;
    let opt =
        |v: Option<f64>, unit: &str| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.1}{unit}"));
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:>2} {:>4} {:<14} {:>7} {:>7} {:>7} {:<24} {:>7} {:>13} {:>12} {:<10} {:>6} {:<8}",
        "ep",
        "seed",
        "attack",
        "onset",
        "alarm",
        "delay",
        "response",
        "sent",
        "ack",
        "offset@alarm",
        "outcome",
        "steps",
        "source"
    );
    for r in results {
        let ack = match (&r.response_outcome, r.response_acked_s) {
            (Some(o), Some(t)) => format!("{o} {t:.1}s"),
            (Some(o), None) => o.clone(),
            _ => "-".to_owned(),
        };
        let _ = writeln!(
            out,
            "{:>2} {:>4} {:<14} {:>7} {:>7} {:>7} {:<24} {:>7} {:>13} {:>12} {:<10} {:>6} {:<8}",
            r.episode,
            r.seed,
            r.attack,
            opt(r.onset_s, "s"),
            opt(r.alarm_s, "s"),
            opt(r.delay_s, "s"),
            r.response.as_deref().unwrap_or("-"),
            opt(r.response_sent_s, "s"),
            ack,
            opt(r.offset_at_alarm_m, "m"),
            r.outcome,
            r.steps,
            r.source,
        );
    }
    out.lines().map(|l| format!("{}\n", l.trim_end())).collect()
}
