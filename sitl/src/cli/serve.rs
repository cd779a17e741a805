//! `driftguard-sitl serve`: put the world behind an ArduCopter-like (or, with
//! `--autopilot px4`, PX4-like) MAVLink endpoint (system 1, component 1); see
//! [`crate::autopilot`].
//!
//! Prints nothing on stdout until the end; with `--exit-on-outcome` the last
//! line on stdout is the JSON summary ([`ServeSummary::to_json_line`]).
//! Ctrl-C ends the process (nothing to flush: the SITL keeps no files).

use crate::autopilot::{
    AutopilotKind, Clock, LinkSpec, ServeConfig, ServeSummary, TickMessage, load_signing_key, serve,
};
use crate::cli::run::parse_attack;
use crate::scenario::Scenario;
use crate::world::World;
use std::path::PathBuf;
use std::time::Duration;

/// Arguments.
#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// Where to serve: udpin:HOST:PORT, udpout:HOST:PORT, tcpin:, tcpout:,
    /// serial:PORT:BAUD.
    #[arg(long, value_name = "ADDR", default_value = "udpout:127.0.0.1:14550")]
    pub connect: String,
    /// Scenario TOML file (default: the embedded fixtures/scenarios/paper.toml).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Seed of every random draw in the episode.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Attack to run (drift, jump, const-velocity, smooth-drift, altitude,
    /// time-push, partial, replay, ramp); nominal when absent.
    #[arg(long, value_name = "NAME")]
    pub attack: Option<String>,
    /// Run the world this many times faster than real time (a number > 0, e.g. 10 or 0.5).
    #[arg(
        long,
        value_name = "X",
        conflicts_with = "lockstep",
        allow_negative_numbers = true
    )]
    pub speedup: Option<f64>,
    /// Advance one tick per tick message from the companion (deterministic).
    #[arg(long)]
    pub lockstep: bool,
    /// Lockstep: advance anyway after this long without a tick message (ms).
    #[arg(long, value_name = "MS", default_value_t = 1000)]
    pub lockstep_timeout_ms: u64,
    /// Lockstep: the message that advances a tick (a MAVLink message name,
    /// or NAMED_VALUE_FLOAT:NAME for one named value).
    #[arg(
        long,
        value_name = "NAME",
        default_value = "SET_POSITION_TARGET_LOCAL_NED"
    )]
    pub tick_message: String,
    /// Exit at the world's outcome and print a JSON summary line.
    #[arg(long)]
    pub exit_on_outcome: bool,
    /// MAVLink 2 signing key file (64 hex characters or 32 raw bytes).
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    /// Our MAVLink system id.
    #[arg(long, default_value_t = 1)]
    pub system_id: u8,
    /// Start with parameter NAME set to VALUE instead of its default (repeatable),
    /// e.g. `--param EK3_SRC2_POSXY=0` for a vehicle not configured for ExternalNav.
    #[arg(long = "param", value_name = "NAME=VALUE", value_parser = parse_param)]
    pub params: Vec<(String, f32)>,
    /// The autopilot to present as: ardupilot (ArduCopter 4.5) or px4 (PX4 1.15:
    /// PX4's modes, default streams, EKF2 parameters and fusion rules).
    #[arg(long, value_name = "NAME", default_value = "ardupilot", value_parser = parse_autopilot)]
    pub autopilot: AutopilotKind,
}

/// `ardupilot` or `px4`.
fn parse_autopilot(s: &str) -> Result<AutopilotKind, String> {
    AutopilotKind::from_name(s).ok_or_else(|| format!("{s:?}: want ardupilot or px4"))
}

/// `NAME=VALUE` with a finite VALUE.
fn parse_param(s: &str) -> Result<(String, f32), String> {
    let (name, value) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?}: want NAME=VALUE"))?;
    let v: f32 = value
        .trim()
        .parse()
        .map_err(|_| format!("{s:?}: {value:?} is not a number"))?;
    if name.is_empty() || !v.is_finite() {
        return Err(format!("{s:?}: want NAME=VALUE with a finite VALUE"));
    }
    Ok((name.trim().to_owned(), v))
}

/// Build the library configuration from the arguments.
///
/// # Errors
/// A bad scenario, attack, tick message, speed-up or signing key.
pub fn config(args: &ServeArgs) -> anyhow::Result<ServeConfig> {
    let scenario = match &args.scenario {
        Some(p) => Scenario::load(p)?,
        None => Scenario::paper()?,
    };
    let attack = args.attack.as_deref().map(parse_attack).transpose()?;
    let world = World::new(&scenario, attack, args.seed)?;
    let clock = if args.lockstep {
        if args.lockstep_timeout_ms == 0 {
            anyhow::bail!("--lockstep-timeout-ms: must be >= 1");
        }
        Clock::Lockstep {
            timeout: Duration::from_millis(args.lockstep_timeout_ms),
            tick: TickMessage::parse(&args.tick_message)?,
        }
    } else {
        let speedup = args.speedup.unwrap_or(1.0);
        // Negative numbers reach this check (`allow_negative_numbers`), so `-3` is
        // told what is wanted rather than clap's "unexpected argument '-3'".
        if !(speedup.is_finite() && speedup > 0.0) {
            anyhow::bail!(
                "--speedup {speedup}: must be > 0 (a number of times real time, e.g. 10 or 0.5)"
            );
        }
        Clock::Realtime { speedup }
    };
    if args.system_id == 0 {
        anyhow::bail!("--system-id: must be 1..=255");
    }
    let signing_key = args
        .signing_key
        .as_deref()
        .map(load_signing_key)
        .transpose()?;
    Ok(ServeConfig {
        world,
        link: LinkSpec::Address(args.connect.clone()),
        clock,
        exit_on_outcome: args.exit_on_outcome,
        signing_key,
        system_id: args.system_id,
        params: args.params.clone(),
        autopilot: args.autopilot,
    })
}

/// Run it.
///
/// # Errors
/// A bad argument (one line naming the flag) or a failed link.
pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    let cfg = config(&args)?;
    // Colours on a terminal only, and never with NO_COLOR set (https://no-color.org).
    let no_color = std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty());
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(!no_color && std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .try_init();
    tracing::info!(
        connect = %args.connect,
        seed = args.seed,
        attack = args.attack.as_deref().unwrap_or("none"),
        lockstep = args.lockstep,
        "driftguard-sitl serve: system {} component 1",
        args.system_id
    );
    if args.autopilot != AutopilotKind::ArduPilot {
        tracing::info!("playing {}", args.autopilot.name());
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let summary: ServeSummary = rt.block_on(serve(cfg, async {
        super::shutdown_signal().await;
        tracing::info!("shutdown requested");
    }))?;
    println!("{}", summary.to_json_line());
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::cli::{Cli, Command};
    use clap::Parser;

    /// `serve --speedup V`: the parsed value, or the one-line error a user reads.
    fn speedup(v: &str) -> Result<Option<f64>, String> {
        let cli = Cli::try_parse_from(["driftguard-sitl", "serve", "--speedup", v])
            .map_err(|e| e.to_string())?;
        let Command::Serve(a) = cli.command else {
            return Err("another command".to_owned());
        };
        super::config(&a).map_err(|e| e.to_string())?;
        Ok(a.speedup)
    }

    /// `serve ARGS…`'s autopilot, or the one-line error a user reads.
    fn autopilot(args: &[&str]) -> Result<crate::autopilot::AutopilotKind, String> {
        let argv = ["driftguard-sitl", "serve"]
            .into_iter()
            .chain(args.iter().copied());
        let cli = Cli::try_parse_from(argv).map_err(|e| e.to_string())?;
        let Command::Serve(a) = cli.command else {
            return Err("another command".to_owned());
        };
        Ok(super::config(&a).map_err(|e| e.to_string())?.autopilot)
    }

    #[test]
    fn autopilot_is_ardupilot_unless_px4_is_named() {
        use crate::autopilot::AutopilotKind as K;
        assert_eq!(autopilot(&[]), Ok(K::ArduPilot));
        assert_eq!(autopilot(&["--autopilot", "ardupilot"]), Ok(K::ArduPilot));
        assert_eq!(autopilot(&["--autopilot", "px4"]), Ok(K::Px4));
        let e = autopilot(&["--autopilot", "inav"]).unwrap_err();
        assert!(e.contains("want ardupilot or px4"), "{e}");
    }

    #[test]
    fn speedup_must_be_a_positive_number_and_says_so() {
        assert_eq!(speedup("10"), Ok(Some(10.0)));
        assert_eq!(speedup("0.5"), Ok(Some(0.5)));
        for bad in ["-3", "0", "-0.5", "inf", "NaN"] {
            let e = speedup(bad).err().unwrap_or_default();
            assert!(e.contains("must be > 0"), "{bad}: {e}");
            assert!(!e.contains("unexpected argument"), "{bad}: {e}");
        }
    }
}
