//! `driftguard eval`: the paper's Figures 2–5 and detection table, then the
//! experiments beyond it, in-process over the same tick as the daemon
//! ([`crate::eval`] does the work: [`crate::eval::pipeline`] calibrates,
//! [`crate::eval::runner`] flies, [`crate::eval::report`] writes the
//! report). `driftguard eval merge DIR... --out DIR` combines `--shard K/N`
//! runs into the same outputs as one run.
//!
//! Outputs in `--out`: `metrics.json`, `metrics.md`, `fig2_training.png`,
//! `fig3_q_distribution.png`, `fig4_q_time.png`, `fig5_detection.png`, `fig6_ins.png` (the `ins` check on one seed of a 1 m/s drag),
//! `episodes.jsonl` (one record per episode), `config.json`; a shard run
//! writes only the last two (plus `shard.json`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;

use super::train::load_scenario;
use crate::agent::Model;
use crate::detect::lstm_ae::LstmAe;
use crate::eval::pipeline::{self, RunOptions};
use crate::eval::{self, EpisodeRecord, EvalConfig, EvalContext, report};

/// The shipped model's training log (for Fig 2 when no --model is given).
const SHIPPED_TRAINING_LOG: &str = include_str!("../../fixtures/model/training_log.csv");

/// Arguments of `driftguard eval`.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct EvalArgs {
    /// `merge DIR... --out DIR`: combine shard outputs.
    #[command(subcommand)]
    pub merge: Option<EvalCommand>,
    /// The run's options (boxed: the CLI enum stays small).
    #[command(flatten)]
    pub opts: Box<EvalOptions>,
}

/// Options of a `driftguard eval` run.
#[derive(Debug, clap::Args)]
pub struct EvalOptions {
    /// Scenario TOML (default: the embedded paper scene).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Model directory (default: the shipped model).
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// Attacked test episodes of the main attack (the paper used 20; its
    /// table is also reported on the first 20).
    #[arg(long, default_value_t = 200)]
    pub episodes: usize,
    /// First test seed (must be in the model's test range).
    #[arg(long)]
    pub seed: Option<u64>,
    /// The main attack.
    #[arg(long, default_value = "drift")]
    pub attack: String,
    /// Nominal flights for the false-alarm rate (default: enough for 10 h).
    #[arg(long)]
    pub nominal_flights: Option<usize>,
    /// Episodes per attack type and per drift-rate level.
    #[arg(long, default_value_t = 50)]
    pub sweep_episodes: usize,
    /// Drift-rate levels, const-velocity speeds in m/s (plus `jump`).
    #[arg(long, value_delimiter = ',', default_value = "5,2,1,0.5")]
    pub rates: Vec<f64>,
    /// Drift-duration levels of the paper's drift attack, T_drift in ticks.
    #[arg(long, value_delimiter = ',', default_value = "25,50,100,200,400")]
    pub durations: Vec<u32>,
    /// Detector that drives the fallback in the mission-outcome runs (default: the
    /// latched any-of `bocpd_dq|ins`, or `bocpd_dq` when the model's table has no
    /// `ins` entry).
    #[arg(long)]
    pub primary: Option<String>,
    /// LSTM-AE file (safetensors, from `--save-lstm-ae` or `detect
    /// --train-lstm-ae`); default: train one on the calibration flights.
    #[arg(long, value_name = "FILE")]
    pub lstm_model: Option<PathBuf>,
    /// Skip the LSTM autoencoder (reported as missing).
    #[arg(long)]
    pub no_lstm_ae: bool,
    /// Nominal calibration flights (seeds calibration_base + j; the first
    /// 50 also train the LSTM-AE).
    #[arg(long, default_value_t = 200)]
    pub calibration_flights: usize,
    /// Attacked calibration flights (main attack, seeds calibration_base + j)
    /// for tuning `bocpd_dq`.
    #[arg(long, default_value_t = 50)]
    pub calibration_attacked: usize,
    /// Worker threads (results do not depend on it).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Run only slice K of N (1-based): `--shard 2/4`.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Output directory (required, except with `merge`, which takes its own).
    #[arg(long, value_name = "DIR", required = true)]
    pub out: Option<PathBuf>,
}

/// `driftguard eval` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum EvalCommand {
    /// Combine the outputs of `--shard K/N` runs.
    Merge {
        /// Shard output directories.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output directory.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
}

fn parse_shard(s: &str) -> anyhow::Result<(usize, usize)> {
    let bad = || anyhow::anyhow!("--shard {s:?}: expected K/N with 1 <= K <= N");
    let (k, n) = s.split_once('/').ok_or_else(bad)?;
    let k: usize = k.trim().parse().map_err(|_| bad())?;
    let n: usize = n.trim().parse().map_err(|_| bad())?;
    if k == 0 || n == 0 || k > n {
        return Err(bad());
    }
    Ok((k, n))
}

fn write(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("{}: cannot write", path.display()))
}

fn read(path: &Path) -> anyhow::Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))
}
/// Run `driftguard eval`.
///
/// # Errors
/// Bad arguments, unreadable inputs, a failing episode, unwritable outputs.
pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    if let Some(EvalCommand::Merge { dirs, out }) = &args.merge {
        return run_merge(dirs, out, started);
    }
    let args = *args.opts;
    let out = args
        .out
        .clone()
        .ok_or_else(|| anyhow::anyhow!("--out DIR is required"))?;
    if args.episodes == 0 {
        anyhow::bail!("--episodes: must be at least 1");
    }
    if args.threads == 0 {
        anyhow::bail!("--threads: must be at least 1");
    }
    if args.rates.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
        anyhow::bail!("--rates: every speed must be finite and > 0");
    }
    let shard = args.shard.as_deref().map(parse_shard).transpose()?;
    let scenario = load_scenario(args.scenario.as_ref())?;
    let model = match &args.model {
        Some(dir) => Model::load(dir)?,
        None => Model::shipped()?,
    };
    let (cal, seed) = pipeline::model_inputs(&model, args.seed)?;
    let seeds = model.meta.seeds;
    std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;

    // Calibration flights (nominal, calibration seeds): q for the LSTM-AE,
    // the innovation statistics for the beyond-the-paper BOCPD.
    // The `ins` check flies with the model's calibrated R (its table's `ins` entry).
    let table = model.meta.detectors.as_ref();
    let ins_cfg = crate::monitor::ins_config(table);
    let data = pipeline::fly_calibration(
        &scenario,
        &model,
        cal,
        &args.attack,
        args.calibration_flights,
        args.calibration_attacked,
        ins_cfg,
    )?;
    let lstm = if args.no_lstm_ae {
        None
    } else if let Some(p) = &args.lstm_model {
        let bytes = std::fs::read(p)
            .with_context(|| format!("--lstm-model {}: cannot read", p.display()))?;
        Some(LstmAe::from_bytes(&bytes).with_context(|| format!("--lstm-model {}", p.display()))?)
    } else {
        if !args.quiet {
            eprintln!(
                "training the LSTM autoencoder on {} nominal calibration flights (pass --lstm-model {} next time)",
                data.lstm_q.len(),
                out.join("lstm_ae.safetensors").display()
            );
        }
        let l = pipeline::train_lstm_ae(&data, seeds.calibration_base)?;
        write(&out.join("lstm_ae.safetensors"), &l.to_bytes()?)?;
        Some(l)
    };
    let (specs, tuning) = pipeline::detector_specs(cal, &data, lstm, table)?;
    if let Some(table) = table
        && !pipeline::table_agrees(&specs, table)
    {
        if (table.nominal_flights, table.attacked_flights)
            == (args.calibration_flights, args.calibration_attacked)
        {
            eprintln!(
                "note: the model's bocpd_dq table (`{}`) differs from a calibration on the same {} + {} flights: it was calibrated for another model or scenario; the monitor uses the table, so calibrate the model's own directory again",
                table.command, table.nominal_flights, table.attacked_flights
            );
        } else {
            eprintln!(
                "note: this run tuned bocpd_dq on {} + {} calibration flights, the model's table (`{}`) on {} + {}: this run's tables score its own tuning, the monitor uses the model's table",
                args.calibration_flights,
                args.calibration_attacked,
                table.command,
                table.nominal_flights,
                table.attacked_flights
            );
        }
    }
    match table {
        Some(t) if t.ins.is_some() => {
            if !pipeline::ins_table_agrees(&data, t) {
                if t.nominal_flights == args.calibration_flights {
                    eprintln!(
                        "note: the model's ins entry (`{}`) has another nominal mu0/sigma0 than the same {} calibration flights give at its R: it was calibrated for another model or scenario; ins uses the table, so calibrate the model's own directory again",
                        t.command, t.nominal_flights
                    );
                } else {
                    eprintln!(
                        "note: the model's ins entry (`{}`, {} calibration flights) has another nominal mu0/sigma0 than this run's {} flights give at its R; ins uses the table",
                        t.command, t.nominal_flights, args.calibration_flights
                    );
                }
            }
        }
        _ => eprintln!(
            "note: the model's detectors table has no `ins` entry: running without ins and bocpd_dq|ins (run `driftguard calibrate --model DIR` to add it)"
        ),
    }
    let primary = args.primary.clone().unwrap_or_else(|| {
        let any_of = crate::monitor::DEFAULT_PRIMARY;
        if specs.iter().any(|s| s.label() == any_of) {
            any_of.to_owned()
        } else {
            crate::monitor::FALLBACK_PRIMARY.to_owned()
        }
    });
    let opts = RunOptions {
        episodes: args.episodes,
        attack: args.attack.clone(),
        nominal_flights: args.nominal_flights,
        sweep_episodes: args.sweep_episodes,
        rates_m_s: args.rates.clone(),
        durations_steps: args.durations.clone(),
        primary,
        calibration_flights: args.calibration_flights,
        calibration_attacked: args.calibration_attacked,
    };
    let cfg = pipeline::eval_config(&opts, seed, &specs, &scenario, &model, tuning)?;
    let my_jobs = eval::jobs::shard(eval::jobs(&cfg)?, shard);
    let ctx = EvalContext {
        scenario,
        model,
        specs,
        ins: ins_cfg,
    };
    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(my_jobs.len() as u64)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} episodes ({rate}, eta {eta})",
        )
        .map(|style| {
            style.with_key(
                "rate",
                |state: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                    let _ = write!(w, "{:.1} episodes/s", state.per_sec());
                },
            )
        })
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let records = eval::run_jobs(&ctx, &cfg, &my_jobs, args.threads, &|| bar.inc(1))?;
    bar.finish();
    let jsonl = eval::records_to_jsonl(&records)?;
    write(
        &out.join("config.json"),
        serde_json::to_string_pretty(&cfg)?.as_bytes(),
    )?;
    if let Some((k, n)) = shard {
        write(&out.join("episodes.jsonl"), jsonl.as_bytes())?;
        write(
            &out.join("shard.json"),
            format!(
                "{{\"shard\":{k},\"of\":{n},\"episodes\":{}}}\n",
                records.len()
            )
            .as_bytes(),
        )?;
        println!(
            "shard {k}/{n}: {} episodes in {:.1} s -> {} (combine with `driftguard eval merge DIR... --out DIR`)",
            records.len(),
            started.elapsed().as_secs_f64(),
            out.display()
        );
        return Ok(());
    }
    // Metrics (and episodes.jsonl) from the parsed records: exactly the
    // path a merge takes, so one run and merged shards agree byte for byte.
    let parsed = eval::records_from_jsonl(&jsonl, "episodes.jsonl")?;
    write(
        &out.join("episodes.jsonl"),
        eval::records_to_jsonl(&parsed)?.as_bytes(),
    )?;
    let training_log = match &args.model {
        Some(dir) => read(&dir.join("training_log.csv"))?,
        None => SHIPPED_TRAINING_LOG.to_string(),
    };
    finish(&cfg, &parsed, &ctx, &training_log, &out, started)
}

fn run_merge(dirs: &[PathBuf], out: &Path, started: Instant) -> anyhow::Result<()> {
    let mut parts = Vec::new();
    for d in dirs {
        let cfg: EvalConfig = serde_json::from_str(&read(&d.join("config.json"))?)
            .with_context(|| format!("{}: not an eval config", d.join("config.json").display()))?;
        let p = d.join("episodes.jsonl");
        let recs = eval::records_from_jsonl(&read(&p)?, &p.display().to_string())?;
        parts.push((cfg, recs));
    }
    let (cfg, parsed) = eval::merge(parts)?;
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    write(
        &out.join("episodes.jsonl"),
        eval::records_to_jsonl(&parsed)?.as_bytes(),
    )?;
    write(
        &out.join("config.json"),
        serde_json::to_string_pretty(&cfg)?.as_bytes(),
    )?;
    // The scenario and model only matter for the figures' training log
    // and dt; the merge uses the embedded defaults' dt unless the shards
    // name another scenario (dt is recorded through the metrics' delay_s).
    let scenario = load_scenario(None)?;
    let model = Model::shipped()?;
    let ctx = EvalContext {
        scenario,
        model,
        specs: Vec::new(),
        ins: crate::monitor::ins::InsConfig::default(),
    };
    finish(&cfg, &parsed, &ctx, SHIPPED_TRAINING_LOG, out, started)
}

/// Column name, in `metrics.md`, of the attacked episodes that alarmed before the onset.
const MD_BEFORE_ONSET: &str = "false-alarm episodes";
/// The same column's name on stdout: distinct from the nominal flights' false alarms.
const STDOUT_BEFORE_ONSET: &str = "attacked episodes alarmed before onset";

/// The summary printed at the end of a run: `metrics.md`'s detection table, with the
/// attacked episodes that alarmed before the onset named as such (`metrics.md` keeps
/// its committed column name), then the nominal flights with a false alarm.
fn stdout_summary(cfg: &EvalConfig, m: &eval::Metrics) -> String {
    use std::fmt::Write as _;
    let mut s = report::summary_table(m).replacen(MD_BEFORE_ONSET, STDOUT_BEFORE_ONSET, 1);
    let counts: Vec<String> = cfg
        .detectors
        .iter()
        .filter_map(|(l, _)| {
            m.nominal
                .detectors
                .get(l)
                .map(|n| format!("{l} {}", n.false_alarm_flights))
        })
        .collect();
    let _ = writeln!(
        s,
        "nominal flights with a false alarm (of {}): {}",
        m.nominal.flights,
        counts.join(", ")
    );
    s
}

fn finish(
    cfg: &EvalConfig,
    records: &[EpisodeRecord],
    ctx: &EvalContext,
    training_log: &str,
    out: &Path,
    started: Instant,
) -> anyhow::Result<()> {
    let dt_s = ctx.scenario.dt_s;
    let m = eval::metrics(cfg, records, dt_s);
    let mut json = serde_json::to_string_pretty(&m)?;
    json.push('\n');
    write(&out.join("metrics.json"), json.as_bytes())?;
    write(
        &out.join("metrics.md"),
        report::markdown(&m, dt_s).as_bytes(),
    )?;
    report::write_figures(
        cfg,
        records,
        training_log,
        ctx.model.meta.train.random_episodes,
        out,
        &m,
    )?;
    // The `ins` figure: one test seed of a 1 m/s drag.
    if let Some(ins) = ctx.specs.iter().position(|s| s.label() == "ins") {
        let tr = eval::figures::fly_ins_track(ctx, cfg.seed)?;
        let alarm = tr.first_alarm_step.get(ins).copied().flatten();
        eval::figures::draw_ins_track(&out.join("fig6_ins.png"), &tr, alarm)?;
    }
    let wall = started.elapsed().as_secs_f64();
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "{}", stdout_summary(cfg, &m))?;
    writeln!(
        stdout,
        "{} episodes, wall time {wall:.1} s -> {}",
        records.len(),
        out.display()
    )?;
    Ok(())
}
