//! `driftguard monitor`: the companion daemon against a MAVLink autopilot.
//!
//! Loads the config (file + flags, [`crate::config`]), builds the tick
//! ([`TickBrain`]), opens the link and runs the tokio shell
//! ([`crate::daemon::run`]) on a current-thread runtime until Ctrl-C
//! (SIGINT) or SIGTERM (systemd's stop), a fatal link error, or the end of the link.
//! What happens to a command in flight at shutdown is documented in
//! [`crate::daemon`]: it is abandoned and listed in the decision log.
//!
//! Restarts (docs/reliability.md, "Restarts and signing"): the decision log and the
//! `--record` tlog are appended, never truncated; the latched alarm, the response
//! state and the signing timestamps are persisted in a state file
//! ([`crate::daemon::state`]) and restored on start (a `restored_alarm` line after
//! `started`); `--clear-alarm` clears the alarm. The state file is `--state-file`,
//! else the config's `state_file`, else [`crate::config::default_state_file`]
//! (`$XDG_STATE_HOME/driftguard/state.json` or `~/.local/state/driftguard/state.json`):
//! a latched alarm survives a restart without any flag; `--no-state-file` opts out.
//!
//! Readiness (docs/fallback.md, "Is the autopilot ready for it?"): `--check` reads the
//! parameters the response needs and exits 0/1 ([`crate::daemon::readiness`]); the
//! running monitor reads them once at connect and reports each problem
//! ([`CoreConfig::readiness`]).

use crate::time::MonitorUs;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context as _;

use crate::config::{MonitorConfig, Overrides};
use crate::daemon::readiness::CheckTiming;
use crate::daemon::state::{SIGNING_SAVE_INTERVAL, StateStore};
use crate::daemon::{self, BrainConfig, Core, CoreConfig, Recorder, TickBrain};
use crate::link::command::CommandConfig;
use crate::link::frame::Outbox;
use crate::link::peer::SyntheticAutopilot;
use crate::link::tlog::TlogWriter;
use crate::link::transport::signing_units;
use crate::link::transport::{Link, LinkOptions, SigningKey};
use crate::link::vocab::Identity;
use crate::link::vocab::TargetSystem;
use crate::monitor::decision_log::{DecisionLog, Event, LogLevel};
use crate::monitor::readiness;

/// Arguments of `driftguard monitor` (each flag overrides the config file's key).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct MonitorArgs {
    /// Connection: udpin:HOST:PORT, udpout:HOST:PORT, tcpin:, tcpout:, serial:PORT:BAUD
    /// [config `connect`, default udpin:0.0.0.0:14550].
    #[arg(long, value_name = "ADDR")]
    pub connect: Option<String>,
    /// fly (the agent flies in GUIDED) or watch (the autopilot flies) [config `mode`, default watch].
    #[arg(long, value_name = "fly|watch")]
    pub mode: Option<String>,
    /// Response policy: alarm | extnav | ekf-source | mode:NAME, comma-separated =
    /// escalation [config `response`, default extnav,ekf-source,mode:land].
    #[arg(long, value_name = "POLICY")]
    pub response: Option<String>,
    /// Model directory (model.json + safetensors) [config `model_dir`, default: the shipped model].
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// JSON-lines decision log, appended (never truncated) [config `decision_log.path`].
    #[arg(long, value_name = "FILE")]
    pub decision_log: Option<PathBuf>,
    /// Decision log level: event (default) or tick (every tick) [config `decision_log.level`].
    #[arg(long, value_name = "event|tick")]
    pub decision_log_level: Option<String>,
    /// Record everything received and sent to this tlog, appended (never truncated)
    /// [config `record`].
    #[arg(long, value_name = "FILE.tlog")]
    pub record: Option<PathBuf>,
    /// MAVLink 2 signing key: 64 hex characters or 32 raw bytes, mode 0600 (refused
    /// when group/world readable or when it looks like a passphrase) [config `signing_key`].
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    /// The vehicle's system id [config `target_system`, default 1: the vehicle is pinned to the address its autopilot HEARTBEAT comes from; other systems are counted, never served].
    #[arg(long, value_name = "SYSID")]
    pub target_system: Option<u8>,
    /// Seconds without an autopilot heartbeat before "link lost" [config
    /// `link.heartbeat_timeout_s`, default 3].
    #[arg(long, value_name = "S")]
    pub heartbeat_timeout: Option<f64>,
    /// State file kept across restarts: the latched alarm, the response state and the
    /// signing timestamps (written atomically and fsynced) [config `state_file`,
    /// default: $XDG_STATE_HOME/driftguard/state.json, else
    /// ~/.local/state/driftguard/state.json, so that a latched alarm survives a
    /// restart without a flag].
    #[arg(long, value_name = "FILE")]
    pub state_file: Option<PathBuf>,
    /// Keep no state file: a restart forgets a latched alarm (for throw-away runs).
    #[arg(long, conflicts_with = "state_file")]
    pub no_state_file: bool,
    /// Clear the latched alarm kept in the state file (`--state-file`, the config's
    /// `state_file`, or the default path), print what was cleared, and exit. Stop the monitor first: a
    /// running monitor keeps its alarm.
    #[arg(long)]
    pub clear_alarm: bool,
    /// The `ins` check's vehicle profile: `real` (the shipped real-vehicle profile),
    /// `sitl` (the model's table, for the bundled simulator) or a FILE written by
    /// `driftguard calibrate --logs` [config `profile`, default real].
    #[arg(long, value_name = "real|sitl|FILE")]
    pub profile: Option<String>,
    /// Check once whether the configured response can work on this autopilot: wait
    /// for its HEARTBEAT (10 s), read the parameters each step needs
    /// (PARAM_REQUEST_READ, 3 s), print one line per problem and a summary, and exit
    /// 0 when every step is ready, 1 otherwise (a parameter not answered is not ready).
    #[arg(long, conflicts_with_all = ["clear_alarm", "bench"])]
    pub check: bool,
    /// The vehicle's flight stack, when known before the start: with `px4` a response
    /// step PX4 has no equivalent for (mode:BRAKE, …) refuses to start (otherwise the
    /// first HEARTBEAT tells, and such a step is said then and skipped at the alarm).
    #[arg(long, value_name = "ardupilot|px4", value_parser = ["ardupilot", "px4"])]
    pub autopilot: Option<String>,
    /// TOML config file (see `driftguard::config` for every key).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the tick latency (decoded message in → decision out) over N synthetic
    /// fixes, p50/p99, and exit.
    #[arg(long, value_name = "N")]
    pub bench: Option<u64>,
}

impl MonitorArgs {
    /// The flags as config overrides.
    #[must_use]
    pub fn overrides(&self) -> Overrides {
        Overrides {
            connect: self.connect.clone(),
            mode: self.mode.clone(),
            response: self.response.clone(),
            model_dir: self.model.clone(),
            decision_log: self.decision_log.clone(),
            decision_log_level: self.decision_log_level.clone(),
            record: self.record.clone(),
            signing_key: self.signing_key.clone(),
            state_file: self.state_file.clone(),
            target_system: self.target_system,
            heartbeat_timeout_s: self.heartbeat_timeout,
            profile: self.profile.clone(),
        }
    }
}

/// The core's configuration from the validated config.
#[must_use]
pub fn core_config(cfg: &MonitorConfig) -> CoreConfig {
    CoreConfig {
        mode: cfg.mode,
        target: cfg
            .target_system
            .map_or(TargetSystem::FirstAutopilot, TargetSystem::Fixed),
        heartbeat_timeout_us: cfg.heartbeat_timeout_us,
        streams: cfg.streams,
        commands: CommandConfig {
            ack_timeout_us: cfg.ack_timeout_us,
            max_attempts: cfg.max_attempts,
            ..CommandConfig::default()
        },
        response_text: cfg.response.spec(),
        passive: false,
        readiness: None,
    }
}

/// The brain's configuration from the validated config.
#[must_use]
pub fn brain_config(cfg: &MonitorConfig) -> BrainConfig {
    BrainConfig {
        mode: cfg.mode,
        model_dir: cfg.model_dir.clone(),
        goal_enu_m: cfg.goal_enu_m,
        obstacle_radius_m: cfg.obstacle_radius_m,
        detector: cfg.detector.clone(),
        response: cfg.response.clone(),
        profile: cfg.profile.clone(),
    }
}

/// The decision log the config asks for.
///
/// # Errors
/// When the file cannot be created.
pub fn decision_log(cfg: &MonitorConfig) -> anyhow::Result<DecisionLog> {
    Ok(match &cfg.decision_log {
        Some(p) => DecisionLog::create(p, cfg.decision_log_level)?,
        None => DecisionLog::disabled(),
    })
}

/// Link options for the config (our identity is set per send from the vehicle's id).
///
/// # Errors
/// When the signing key cannot be loaded.
pub fn link_options(cfg: &MonitorConfig) -> anyhow::Result<LinkOptions> {
    let signing = match &cfg.signing_key {
        // The error's Display already holds its source: no chain (one line).
        Some(p) => Some(SigningKey::load(p).map_err(|e| anyhow::anyhow!("{e}"))?),
        None => None,
    };
    Ok(LinkOptions {
        recv_timeout: Duration::from_millis(cfg.recv_timeout_ms),
        signing,
        ..LinkOptions::new(Identity::companion(cfg.target_system.unwrap_or(1)))
    })
}

/// Run `driftguard monitor`.
///
/// # Errors
/// A one-line reason: bad config (naming the key), model, link, or log files.
pub fn run(args: MonitorArgs) -> anyhow::Result<()> {
    let mut cfg = MonitorConfig::load(args.config.as_deref(), &args.overrides())?;
    if args.autopilot.as_deref() == Some("px4") {
        crate::monitor::px4::check_policy(&cfg.response)?;
    }
    if let Some(n) = args.bench {
        return bench(&cfg, n);
    }
    if args.check {
        return check(&cfg);
    }
    let (state_path, state_source) = state_file(&cfg, args.no_state_file)?;
    cfg.state_file = state_path;
    if args.clear_alarm {
        return clear_alarm(&cfg);
    }
    let store = match &cfg.state_file {
        Some(p) => Some(Arc::new(
            StateStore::open(p).map_err(|e| anyhow::anyhow!("{e}"))?,
        )),
        None => None,
    };
    let mut brain = TickBrain::from_config(&brain_config(&cfg))?;
    let restored = store
        .as_ref()
        .and_then(|s| s.snapshot().alarm)
        .map(|alarm| {
            let response = brain.restore(&alarm);
            Event::RestoredAlarm {
                first_alarm_us: alarm.first_alarm_us,
                response: response.to_owned(),
                state_file: cfg
                    .state_file
                    .as_ref()
                    .map(|p| p.display().to_string())
                    .unwrap_or_default(),
            }
        });
    if let Some(s) = &store {
        brain = brain.with_state_store(Arc::clone(s));
    }
    let log = decision_log(&cfg)?;
    let options = link_options(&cfg)?;
    let recorder: Option<Recorder> = match &cfg.record {
        Some(p) => {
            // Appended, never truncated: a restart keeps every record written before.
            let file =
                crate::link::tlog::open_append(p).map_err(|e| anyhow::anyhow!("--record {e}"))?;
            Some(TlogWriter::new(Box::new(std::io::BufWriter::new(file))))
        }
        None => None,
    };
    // The live monitor reads the parameters its response needs at connect.
    let core_cfg = CoreConfig {
        readiness: Some(cfg.response.clone()),
        ..core_config(&cfg)
    };
    let mut core = Core::new(core_cfg, brain, log)?;
    if let Some(s) = &store {
        // A parameter the response changes (PX4's EKF2_GPS_CTRL) is kept there too.
        core = core.with_state_store(Arc::clone(s));
    }
    if let Some(event) = &restored {
        core.log_event(event)?;
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let state_text = cfg.state_file.as_ref().map_or_else(
        || format!("none ({})", state_source.describe()),
        |p| format!("{} ({})", p.display(), state_source.describe()),
    );
    let profile_text = match &cfg.profile {
        Some(p) if cfg.profile_text.is_none() => format!(
            "{} (the default; --profile sitl for the bundled simulator)",
            p.name
        ),
        Some(p) => p.name.clone(),
        None => "sitl (the model's table)".to_owned(),
    };
    tracing::info!(connect = %cfg.connect, mode = cfg.mode.name(), response = %cfg.response.spec(), profile = %profile_text, state_file = %state_text, "driftguard monitor starting");
    if state_source == StateSource::NoHome {
        tracing::warn!(
            "no state file: neither XDG_STATE_HOME nor HOME is set, so a restart forgets a latched alarm (give --state-file FILE)"
        );
    }
    let (summary, signing) = runtime.block_on(async {
        let link = Arc::new(
            Link::connect(&cfg.connect, options)
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?,
        );
        let saver = store.as_ref().map(|s| restore_signing(&link, s));
        let result = daemon::run(Arc::clone(&link), &mut core, recorder, async {
            driftguard_sitl::cli::shutdown_signal().await;
            tracing::info!("shutdown requested");
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"));
        if let Some(saver) = saver {
            saver.abort();
        }
        if let Some(s) = &store
            && let Err(e) = s.set_signing(link.signing_timestamps(true))
        {
            tracing::error!(%e, "signing timestamps not saved at shutdown");
        }
        result.map(|summary| (summary, signing_report(&link, cfg.signing_key.is_some())))
    })?;
    let s = core.stats();
    println!(
        "monitor stopped ({:?}): {} frames, {} ticks, {} rejected, {} from other systems, {} parse errors ({} unknown enums), {} sent, {} send failures, {} not sent before the autopilot was heard, alarm {}",
        summary.stop,
        summary.shell.received,
        daemon::Brain::ticks(core.brain()),
        s.rejected,
        s.other_system,
        summary.shell.parse_errors,
        summary.shell.invalid_enum,
        summary.shell.sent,
        summary.shell.send_failures,
        summary.shell.unsent_no_peer,
        core.brain().monitor().latched(),
    );
    if let Some(line) = signing {
        println!("{line}");
    }
    if s.companion_commands > 0 {
        println!(
            "commands to the companion: {}, of which {} re-admitted GNSS",
            s.companion_commands, s.gnss_resumes
        );
    }
    let i = core.brain().inertial_stats();
    println!(
        "inertial: {} IMU and {} baro samples to the monitor, {} unpaired (no attitude), {} of another IMU source, {} dropped, {} dropped for their stamp, ins {}",
        i.imu_pushed,
        i.baro_pushed,
        i.imu_unpaired,
        i.imu_other_source,
        i.dropped,
        s.sample_stamps_dropped,
        match core.brain().monitor().ins_status() {
            crate::monitor::InsStatus::Available => "available".to_owned(),
            crate::monitor::InsStatus::Unavailable(why) => format!("unavailable ({why})"),
        },
    );
    Ok(())
}

/// `--check`: read the parameters the response needs, print one line per finding
/// (problems only, each step's `ready` line otherwise) and the summary; an error
/// (exit 1) unless every step is ready. Touches no state file and no decision log.
fn check(cfg: &MonitorConfig) -> anyhow::Result<()> {
    let options = link_options(cfg)?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let target = cfg
        .target_system
        .map_or(TargetSystem::FirstAutopilot, TargetSystem::Fixed);
    let answers = runtime.block_on(async {
        let link = Link::connect(&cfg.connect, options)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        // The table (ArduPilot's or PX4's) follows the vehicle's HEARTBEAT.
        let names_for = |stack| readiness::needed_params_for(&cfg.response, stack);
        daemon::readiness::read_params_for(&link, target, names_for, CheckTiming::default())
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))
    })?;
    let findings = readiness::assess_for(
        &cfg.response,
        &answers.values,
        answers.waited,
        answers.stack,
    );
    for f in &findings {
        println!("{f}");
    }
    let summary = readiness::Summary::of(&findings);
    println!("{summary}");
    if !summary.all_ready() {
        let problems = findings.iter().filter(|f| f.is_problem()).count();
        anyhow::bail!(
            "the response {} is not ready on system {}: {problems} problem(s)",
            cfg.response.spec(),
            answers.system_id
        );
    }
    Ok(())
}

/// Where the state file of [`state_file`] comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StateSource {
    /// `--state-file` or the config's `state_file`.
    Configured,
    /// [`crate::config::default_state_file`].
    Default,
    /// `--no-state-file`.
    OptedOut,
    /// No default: neither XDG_STATE_HOME nor HOME is set.
    NoHome,
}

impl StateSource {
    fn describe(self) -> &'static str {
        match self {
            Self::Configured => "configured",
            Self::Default => "the default; --state-file to move it, --no-state-file for none",
            Self::OptedOut => "--no-state-file: a restart forgets a latched alarm",
            Self::NoHome => "no HOME for the default",
        }
    }
}

/// The state file to keep: the configured one (flag or config), else the default
/// path (its directory created, mode 0700 on Unix), none with `--no-state-file`.
/// Logs nothing: the start-up line says which (a bad flag or key is still the only
/// line printed).
fn state_file(
    cfg: &MonitorConfig,
    opt_out: bool,
) -> anyhow::Result<(Option<PathBuf>, StateSource)> {
    if opt_out {
        return Ok((None, StateSource::OptedOut));
    }
    if let Some(p) = &cfg.state_file {
        return Ok((Some(p.clone()), StateSource::Configured));
    }
    let Some(p) = crate::config::default_state_file() else {
        return Ok((None, StateSource::NoHome));
    };
    if let Some(dir) = p.parent() {
        let mut b = std::fs::DirBuilder::new();
        b.recursive(true);
        #[cfg(unix)]
        std::os::unix::fs::DirBuilderExt::mode(&mut b, 0o700);
        b.create(dir)
            .with_context(|| format!("state file directory {}", dir.display()))?;
    }
    Ok((Some(p), StateSource::Default))
}

/// The stop summary's signing line (`None` without a key): the frames signing
/// dropped, by reason, where the link counts them (UDP), else why there is no count.
fn signing_report(link: &Link, keyed: bool) -> Option<String> {
    if !keyed {
        return None;
    }
    Some(match link.signing_drops() {
        Some(d) => format!(
            "signing: dropped {} unsigned, {} with a bad signature, {} replayed frames",
            d.unsigned, d.bad_signature, d.replayed
        ),
        None => format!(
            "signing: unsigned and wrongly signed frames are not counted on {} (the mavlink crate's signed reader drops them without telling); {} replayed frames dropped",
            link.address(),
            link.replays_rejected()
        ),
    })
}

/// Restore the link's signing timestamps from the state file (with a margin of two
/// save intervals unless the last save was a clean shutdown's), save them at once
/// (no longer "clean"), and start the task that saves them every
/// [`SIGNING_SAVE_INTERVAL`] while they change.
fn restore_signing(link: &Arc<Link>, store: &Arc<StateStore>) -> tokio::task::JoinHandle<()> {
    if let Some(saved) = store.snapshot().signing {
        link.restore_signing(&saved, signing_units(SIGNING_SAVE_INTERVAL * 2));
        tracing::info!(
            streams = saved.streams.len(),
            clean = saved.clean_shutdown,
            "signing timestamps restored"
        );
    }
    let save = |link: &Link, store: &StateStore| {
        if let Some(t) = link.signing_timestamps(false)
            && let Err(e) = store.set_signing(Some(t))
        {
            tracing::error!(%e, "signing timestamps not saved");
        }
    };
    save(link, store);
    let (link, store) = (Arc::clone(link), Arc::clone(store));
    tokio::spawn(async move {
        let mut every = tokio::time::interval(SIGNING_SAVE_INTERVAL);
        every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            every.tick().await;
            if link.signing_changed() {
                let (link, store) = (Arc::clone(&link), Arc::clone(&store));
                // fsync off the core's thread.
                let _ = tokio::task::spawn_blocking(move || save(&link, &store)).await;
            }
        }
    })
}

/// `--clear-alarm`: remove the latched alarm from the state file, keep the rest.
fn clear_alarm(cfg: &MonitorConfig) -> anyhow::Result<()> {
    let Some(path) = &cfg.state_file else {
        anyhow::bail!(
            "--clear-alarm: no state file (--no-state-file, or no HOME for the default): give --state-file FILE"
        );
    };
    if !path.exists() {
        println!("{}: no state file, nothing cleared", path.display());
        return Ok(());
    }
    let store = StateStore::open(path).map_err(|e| anyhow::anyhow!("{e}"))?;
    match store.snapshot().alarm {
        Some(alarm) => {
            store.set_alarm(None).map_err(|e| anyhow::anyhow!("{e}"))?;
            println!(
                "cleared from {}: {}; signing timestamps kept",
                path.display(),
                alarm.describe()
            );
        }
        None => println!("{}: no alarm latched, nothing cleared", path.display()),
    }
    // A parameter the response changed cannot be restored from here (the monitor is
    // stopped): it is marked due, and the monitor restores it at its next connection.
    for p in store
        .restore_params_due()
        .map_err(|e| anyhow::anyhow!("{e}"))?
    {
        println!(
            "{}: {}; the monitor sets it back to {} at its next connection to the vehicle (start it now, or set {} = {} yourself)",
            path.display(),
            p.describe(),
            p.original,
            p.name,
            p.original
        );
    }
    Ok(())
}

/// `--bench N`: the core on N synthetic GNSS fixes (decode → tick → messages out),
/// with the decision log at the default event level and at tick level (every line
/// serialised), written to a sink.
fn bench(cfg: &MonitorConfig, n: u64) -> anyhow::Result<()> {
    for level in [LogLevel::Event, LogLevel::Tick] {
        bench_level(cfg, n, level)?;
    }
    Ok(())
}

/// Resident set size of this process in bytes (Linux `/proc/self/statm`, 4 KiB pages),
/// `None` elsewhere.
fn rss_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

fn mib(b: Option<u64>) -> String {
    b.map_or_else(
        || "-".to_owned(),
        |b| format!("{:.1} MiB", b as f64 / 1_048_576.0),
    )
}

/// Latency histogram of fixed size (10 ns buckets up to 2 ms, the rest counted
/// apart): percentiles over any N without a per-tick allocation, so the bench's own
/// memory does not grow with N.
struct Histogram {
    buckets: Vec<u32>,
    over: u64,
    max_ns: u64,
    count: u64,
}

impl Histogram {
    const BUCKET_NS: u64 = 10;
    const BUCKETS: usize = 200_000;

    fn new() -> Self {
        Self {
            buckets: vec![0; Self::BUCKETS],
            over: 0,
            max_ns: 0,
            count: 0,
        }
    }

    fn record(&mut self, ns: u64) {
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        match self
            .buckets
            .get_mut(usize::try_from(ns / Self::BUCKET_NS).unwrap_or(usize::MAX))
        {
            Some(b) => *b = b.saturating_add(1),
            None => self.over += 1,
        }
    }

    /// The p-quantile in µs (the upper edge of its bucket; the max beyond the range).
    fn quantile_us(&self, p: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((self.count as f64 - 1.0) * p).round() as u64 + 1;
        let mut seen = 0u64;
        for (i, &c) in self.buckets.iter().enumerate() {
            seen += u64::from(c);
            if seen >= rank {
                return ((i as u64 + 1) * Self::BUCKET_NS).min(self.max_ns) as f64 / 1_000.0;
            }
        }
        self.max_ns as f64 / 1_000.0
    }
}

fn bench_level(cfg: &MonitorConfig, n: u64, level: LogLevel) -> anyhow::Result<()> {
    let brain = TickBrain::from_config(&brain_config(cfg))?;
    let log = DecisionLog::new(Box::new(std::io::sink()), level);
    let mut core = Core::new(core_config(cfg), brain, log)?;
    let ap = SyntheticAutopilot { system_id: 1 };
    let mut out = Outbox::default();
    let hb = ap.heartbeat(4);
    core.on_frame(MonitorUs::ZERO, &hb, &mut out)?;
    core.on_frame(
        MonitorUs::ZERO,
        &ap.home_position(473_977_420, 85_455_940, 488_000),
        &mut out,
    )?;
    let mut hist = Histogram::new();
    // A progress line every 10 % for big N (with the RSS so far), the RSS at 1 %
    // (after the warm-up) and at the end.
    let tenth = if n >= 100_000 { n / 10 } else { u64::MAX };
    let mut rss_early = None;
    for i in 0..n {
        let lat = 473_977_420 + i32::try_from(i).unwrap_or(0) * 10;
        let fix = ap.gps_fix_3d(1_000_000 + i * 200_000, lat, 85_455_940, 508_000);
        let now_us = MonitorUs::from_us(1_000_000 + i * 200_000);
        if i % 5 == 0 {
            core.on_frame(now_us, &hb, &mut out)?;
        }
        // The estimator too (the tick navigates on it after an ekf-source response).
        let est = ap.global_position(
            u32::try_from(now_us.as_us() / 1000).unwrap_or(u32::MAX),
            lat,
            85_455_940,
            508_000,
            20_000,
            55,
        );
        core.on_frame(now_us, &est, &mut out)?;
        out.clear();
        let t0 = std::time::Instant::now();
        core.on_frame(now_us, &fix, &mut out)?;
        hist.record(u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX));
        if i + 1 == n.div_ceil(100) {
            rss_early = rss_bytes();
        }
        if (i + 1) % tenth == 0 && i + 1 < n {
            println!(
                "  {:>3} %: {} ticks, p50 {:.2} us, p99 {:.2} us so far, RSS {}",
                (i + 1) * 100 / n,
                i + 1,
                hist.quantile_us(0.5),
                hist.quantile_us(0.99),
                mib(rss_bytes())
            );
        }
    }
    let support: Vec<String> = core
        .brain()
        .monitor()
        .decision()
        .detectors
        .iter()
        .filter_map(|r| match r.verdict.diagnostics {
            crate::detect::Diagnostics::Bocpd { support, .. } => {
                Some(format!("{} {support}", r.label))
            }
            _ => None,
        })
        .collect();
    let support = support.join(", ");
    println!(
        "tick latency over {n} fixes, decision log level {level:?} (decoded GPS_RAW_INT in -> decision + messages out): p50 {:.2} us, p99 {:.2} us, max {:.2} us; BOCPD support at the end {support}; RSS at 1 % {}, at the end {}",
        hist.quantile_us(0.5),
        hist.quantile_us(0.99),
        hist.max_ns as f64 / 1_000.0,
        mib(rss_early),
        mib(rss_bytes()),
    );
    Ok(())
}
