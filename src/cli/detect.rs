//! `driftguard detect`: run one change detector over a column of a CSV file
//! (or stdin) and write the per-row verdicts as CSV to stdout.
//!
//! Input: a header row, then one row per observation; the column named by
//! `--column` (default `x`) is read. Cells may be quoted with `"` (a `""`
//! inside quotes is a literal quote); blank lines are skipped; `t` counts
//! data rows from 1. Any bad input (no header, no data rows, missing column,
//! a row too short, an empty / non-numeric / NaN / infinite cell) or invalid
//! parameter stops the run with one line naming the row or flag, and a
//! non-zero exit.
//!
//! Output (`alarm` is 1 or 0; numbers in Rust's shortest round-trip form):
//! - `bocpd`, `bocpd-t`: `t,x,map_run_length,alarm`; with `--posterior FILE`,
//!   also the long CSV `t,run_length,log_prob` of every kept run length after
//!   each step (shortest run first).
//! - `bocpd-dq`: `t,x,dq,map_run_length,alarm` — the monitor's `bocpd_dq`, BOCPD on
//!   the increment Δq_t = x_t − x_{t−1} of the one column read, with the calibrated
//!   parameters of the model's `detectors` table (`--model DIR`, default the shipped
//!   model); `dq` and `map_run_length` are empty on the first row (no increment yet).
//! - `page-hinkley`: `t,x,alarm`.
//! - `lstm-ae` with `--lstm-model FILE`: `t,x,error,alarm` (`error` empty
//!   until a full window has been seen). With `--train-lstm-ae FILE` instead:
//!   fly nominal episodes with the shipped agent, train, write FILE, print the
//!   model's metadata as JSON.

use crate::agent::BocpdParams;
use crate::detect::bocpd::{
    Bocpd, BocpdConfig, ConjugateModel, GaussianKnownVariance, NormalGamma,
};
use crate::detect::lstm_ae::{LstmAe, LstmAeConfig, LstmAeError};
use crate::detect::page_hinkley::{PageHinkley, PageHinkleyConfig, PhMode};
use crate::detect::{Detector, Diagnostics, Sample};
use crate::monitor::detectors::DetectorSpec;
use crate::{agent::CALIBRATION_SEED_BASE, agent::Model, train::fly_episode};
use anyhow::{Context, bail};
use driftguard_sitl::scenario::Scenario;
use std::io::{BufWriter, Read, Write};
use std::path::PathBuf;

/// Which detector to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DetectorKind {
    /// BOCPD, known-variance Gaussian model (the paper's).
    Bocpd,
    /// BOCPD, Normal-Gamma model (Student-t predictive).
    BocpdT,
    /// BOCPD on the increment Δq of the column (the monitor's `bocpd_dq`), with the
    /// model's calibrated parameters (`--model DIR`; `--hazard`, `--tau`,
    /// `--warmup` override them).
    #[value(name = "bocpd-dq", alias = "bocpd_dq")]
    BocpdDq,
    /// Page-Hinkley (River 0.26 semantics).
    PageHinkley,
    /// LSTM encoder-decoder on windows (Malhotra et al.); needs
    /// `--lstm-model FILE`, or `--train-lstm-ae FILE` to make one.
    LstmAe,
}

/// Arguments of `driftguard detect`.
#[derive(Debug, clap::Args)]
#[command(
    allow_negative_numbers = true,
    after_help = "Every detector here reads one column (bocpd-dq differences it itself). \
The monitor's other detectors need more than one column and run only in `monitor`, \
`replay`, `rehearse` and `eval`: threshold (the receiver's chi-square residual and the \
fix's position innovation), bocpd_innovation (the fixes and the commanded velocity), \
ins (IMU, ATTITUDE, SCALED_PRESSURE and the fixes) and their any-of bocpd_dq|ins.\n\n\
Example on the shipped attacked series (onset at tick 100):\n  \
driftguard detect --input fixtures/series/q.csv --column q --detector bocpd-dq"
)]
pub struct DetectArgs {
    /// CSV file with a header row (stdin when absent).
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Name of the column to read.
    #[arg(long, default_value = "x")]
    pub column: String,
    /// The detector.
    #[arg(long, value_enum)]
    pub detector: DetectorKind,
    /// The detector's parameters (boxed: they are most of the struct's size).
    #[command(flatten)]
    pub params: Box<DetectParams>,
}

/// The detectors' parameters; each applies to some detectors only.
#[derive(Debug, clap::Args)]
pub struct DetectParams {
    /// BOCPD: prior mean μ0 of the segment mean.
    #[arg(long)]
    pub mu0: Option<f64>,
    /// bocpd: prior variance σ0² of the segment mean.
    #[arg(long)]
    pub var0: Option<f64>,
    /// bocpd: known observation variance σ².
    #[arg(long)]
    pub obs_var: Option<f64>,
    /// bocpd-t: prior pseudo-count κ0.
    #[arg(long)]
    pub kappa0: Option<f64>,
    /// bocpd-t: prior shape α0.
    #[arg(long)]
    pub alpha0: Option<f64>,
    /// bocpd-t: prior rate β0.
    #[arg(long)]
    pub beta0: Option<f64>,
    /// BOCPD: constant hazard H in (0, 1).
    #[arg(long)]
    pub hazard: Option<f64>,
    /// BOCPD: alarm when the MAP run length is at most τ [default: 10].
    #[arg(long)]
    pub tau: Option<u64>,
    /// BOCPD: no alarm during the first N observations [default: 50].
    #[arg(long)]
    pub warmup: Option<u64>,
    /// BOCPD: prune run lengths below this posterior, 0 = never [default: 1e-10].
    #[arg(long)]
    pub prune: Option<f64>,
    /// BOCPD: write the kept posterior after every step to FILE
    /// (`t,run_length,log_prob`).
    #[arg(long)]
    pub posterior: Option<PathBuf>,

    /// page-hinkley: values needed before a detection.
    #[arg(long)]
    pub min_instances: Option<u64>,
    /// page-hinkley: tolerated change δ.
    #[arg(long)]
    pub delta: Option<f64>,
    /// page-hinkley: detection threshold λ.
    #[arg(long)]
    pub threshold: Option<f64>,
    /// page-hinkley: forgetting factor α.
    #[arg(long)]
    pub alpha: Option<f64>,
    /// page-hinkley: direction watched.
    #[arg(long, value_enum)]
    pub mode: Option<PhMode>,

    /// bocpd-dq: the model directory whose `detectors` table gives the parameters
    /// [default: the shipped model].
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,

    /// lstm-ae: the trained model file (safetensors).
    #[arg(long)]
    pub lstm_model: Option<PathBuf>,
    /// lstm-ae: instead of reading a CSV, fly nominal episodes with the
    /// shipped agent, train on their q and write the model to FILE.
    #[arg(long)]
    pub train_lstm_ae: Option<PathBuf>,
    /// lstm-ae training: nominal episodes to fly [default: 50].
    #[arg(long)]
    pub episodes: Option<u64>,
    /// lstm-ae training: window length L [default: 20].
    #[arg(long)]
    pub window: Option<usize>,
    /// lstm-ae training: hidden size H [default: 16].
    #[arg(long)]
    pub hidden: Option<usize>,
    /// lstm-ae training: epochs [default: 30].
    #[arg(long)]
    pub epochs: Option<usize>,
    /// lstm-ae training: threshold = mean + k·std of held-out errors [default: 3].
    #[arg(long)]
    pub k_sigma: Option<f64>,
    /// lstm-ae training: seed of weights and shuffling [default: 1].
    #[arg(long)]
    pub seed: Option<u64>,
}

/// Run `driftguard detect`.
///
/// # Errors
/// Bad input or parameters (one line naming the row or flag), or I/O errors.
pub fn run(args: DetectArgs) -> anyhow::Result<()> {
    check_flags(&args)?;
    if let Some(out) = &args.params.train_lstm_ae {
        return train_lstm_ae(&args, out);
    }
    let text = match &args.input {
        Some(p) => std::fs::read_to_string(p)
            .with_context(|| format!("--input {}: cannot read", p.display()))?,
        None => {
            let mut s = String::new();
            std::io::stdin()
                .read_to_string(&mut s)
                .context("stdin: cannot read")?;
            s
        }
    };
    let xs = read_column(&text, &args.column)?;
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    match args.detector {
        DetectorKind::Bocpd => {
            let model = GaussianKnownVariance::new(
                need(args.params.mu0, "mu0", args.detector)?,
                need(args.params.var0, "var0", args.detector)?,
                need(args.params.obs_var, "obs-var", args.detector)?,
            )
            .map_err(flag_error)?;
            run_bocpd(model, &args, &xs, &mut out)?;
        }
        DetectorKind::BocpdT => {
            let model = NormalGamma::new(
                need(args.params.mu0, "mu0", args.detector)?,
                need(args.params.kappa0, "kappa0", args.detector)?,
                need(args.params.alpha0, "alpha0", args.detector)?,
                need(args.params.beta0, "beta0", args.detector)?,
            )
            .map_err(flag_error)?;
            run_bocpd(model, &args, &xs, &mut out)?;
        }
        DetectorKind::BocpdDq => run_bocpd_dq(&args, &xs, &mut out)?,
        DetectorKind::PageHinkley => {
            let cfg = PageHinkleyConfig {
                min_instances: need(args.params.min_instances, "min-instances", args.detector)?,
                delta: need(args.params.delta, "delta", args.detector)?,
                threshold: need(args.params.threshold, "threshold", args.detector)?,
                alpha: need(args.params.alpha, "alpha", args.detector)?,
                mode: need(args.params.mode, "mode", args.detector)?,
            };
            let mut d = PageHinkley::new(cfg).map_err(flag_error)?;
            if args.params.lstm_model.is_some() {
                bail!("--lstm-model does not apply to --detector page-hinkley");
            }
            writeln!(out, "t,x,alarm")?;
            for (i, &x) in xs.iter().enumerate() {
                let alarm = d.observe(x).unwrap_or(false);
                writeln!(out, "{},{},{}", i + 1, x, u8::from(alarm))?;
            }
        }
        DetectorKind::LstmAe => {
            let path = need(args.params.lstm_model.clone(), "lstm-model", args.detector)?;
            let bytes = std::fs::read(&path)
                .with_context(|| format!("--lstm-model {}: cannot read", path.display()))?;
            let mut d = LstmAe::from_bytes(&bytes)
                .with_context(|| format!("--lstm-model {}", path.display()))?;
            writeln!(out, "t,x,error,alarm")?;
            for (i, &x) in xs.iter().enumerate() {
                let v = d.update(&Sample::scalar(x));
                let err = match v.diagnostics {
                    Diagnostics::LstmAe { error: Some(e), .. } => e.to_string(),
                    _ => String::new(),
                };
                writeln!(out, "{},{},{},{}", i + 1, x, err, u8::from(v.alarm))?;
            }
        }
    }
    out.flush().context("stdout: cannot write")?;
    Ok(())
}

/// Name of a detector as the `--detector` flag spells it.
fn kind_name(k: DetectorKind) -> &'static str {
    match k {
        DetectorKind::Bocpd => "bocpd",
        DetectorKind::BocpdT => "bocpd-t",
        DetectorKind::BocpdDq => "bocpd-dq",
        DetectorKind::PageHinkley => "page-hinkley",
        DetectorKind::LstmAe => "lstm-ae",
    }
}

/// `--detector bocpd-dq`: the monitor's own `bocpd_dq` detector (built by the same
/// factory, [`DetectorSpec::bocpd_dq`]) on the increments of `xs`, one per row; the
/// first row has none and is fed as a gap, as the monitor's first tick is.
fn run_bocpd_dq(a: &DetectArgs, xs: &[f64], out: &mut impl Write) -> anyhow::Result<()> {
    let (model, source) = match &a.params.model {
        Some(dir) => (
            Model::load(dir).with_context(|| format!("--model {}", dir.display()))?,
            dir.display().to_string(),
        ),
        None => (
            Model::shipped().context("the shipped model")?,
            "the shipped model".to_owned(),
        ),
    };
    let Some(table) = model.meta.detectors.as_ref() else {
        bail!(
            "--detector bocpd-dq: {source} has no `detectors` table (run `driftguard calibrate --model DIR`)"
        );
    };
    let p = BocpdParams {
        hazard: a.params.hazard.unwrap_or(table.bocpd_dq.hazard),
        tau: a.params.tau.unwrap_or(table.bocpd_dq.tau),
        warmup: a.params.warmup.unwrap_or(table.bocpd_dq.warmup),
        ..table.bocpd_dq
    };
    let mut slot = DetectorSpec::bocpd_dq(&p).build().map_err(flag_error)?;
    writeln!(out, "t,x,dq,map_run_length,alarm")?;
    let mut prev: Option<f64> = None;
    for (i, &x) in xs.iter().enumerate() {
        let dq = prev.map_or(f64::NAN, |p| x - p);
        prev = Some(x);
        let v = slot.detector.update(&Sample::scalar(dq));
        let map = match v.diagnostics {
            Diagnostics::Bocpd { map_run_length, .. } if dq.is_finite() => {
                map_run_length.to_string()
            }
            _ => String::new(),
        };
        let dq_text = if dq.is_finite() {
            dq.to_string()
        } else {
            String::new()
        };
        writeln!(out, "{},{x},{dq_text},{map},{}", i + 1, u8::from(v.alarm))?;
    }
    Ok(())
}

fn need<T>(v: Option<T>, flag: &str, k: DetectorKind) -> anyhow::Result<T> {
    v.with_context(|| format!("--{flag} is required with --detector {}", kind_name(k)))
}

fn flag_error(e: crate::detect::DetectError) -> anyhow::Error {
    match e {
        crate::detect::DetectError::InvalidParameter {
            name,
            value,
            requirement,
        } => anyhow::anyhow!("--{name} {value}: {requirement}"),
    }
}

/// Refuse flags that do not apply to the chosen detector (a silent no-op
/// flag is a configuration error waiting to happen).
fn check_flags(a: &DetectArgs) -> anyhow::Result<()> {
    let p = &a.params;
    let given: [(&str, bool, &[DetectorKind]); 25] = {
        use DetectorKind::{Bocpd as A, BocpdDq as D, BocpdT as B, LstmAe as L, PageHinkley as P};
        [
            ("mu0", a.params.mu0.is_some(), &[A, B]),
            ("var0", a.params.var0.is_some(), &[A]),
            ("obs-var", a.params.obs_var.is_some(), &[A]),
            ("kappa0", a.params.kappa0.is_some(), &[B]),
            ("alpha0", a.params.alpha0.is_some(), &[B]),
            ("beta0", a.params.beta0.is_some(), &[B]),
            ("hazard", a.params.hazard.is_some(), &[A, B, D]),
            ("tau", a.params.tau.is_some(), &[A, B, D]),
            ("warmup", a.params.warmup.is_some(), &[A, B, D]),
            ("model", a.params.model.is_some(), &[D]),
            ("prune", a.params.prune.is_some(), &[A, B]),
            ("posterior", a.params.posterior.is_some(), &[A, B]),
            ("min-instances", a.params.min_instances.is_some(), &[P]),
            ("delta", a.params.delta.is_some(), &[P]),
            ("threshold", a.params.threshold.is_some(), &[P]),
            ("alpha", a.params.alpha.is_some(), &[P]),
            ("mode", a.params.mode.is_some(), &[P]),
            ("lstm-model", p.lstm_model.is_some(), &[L]),
            ("train-lstm-ae", p.train_lstm_ae.is_some(), &[L]),
            ("episodes", p.episodes.is_some(), &[L]),
            ("window", p.window.is_some(), &[L]),
            ("hidden", p.hidden.is_some(), &[L]),
            ("epochs", p.epochs.is_some(), &[L]),
            ("k-sigma", p.k_sigma.is_some(), &[L]),
            ("seed", p.seed.is_some(), &[L]),
        ]
    };
    for (flag, present, applies) in given {
        if present && !applies.contains(&a.detector) {
            bail!(
                "--{flag} does not apply to --detector {}",
                kind_name(a.detector)
            );
        }
    }
    let training_only = [
        ("episodes", p.episodes.is_some()),
        ("window", p.window.is_some()),
        ("hidden", p.hidden.is_some()),
        ("epochs", p.epochs.is_some()),
        ("k-sigma", p.k_sigma.is_some()),
        ("seed", p.seed.is_some()),
    ];
    if p.train_lstm_ae.is_none() {
        if let Some((flag, _)) = training_only.iter().find(|(_, g)| *g) {
            bail!("--{flag} only applies with --train-lstm-ae");
        }
    } else if p.lstm_model.is_some() || a.input.is_some() {
        bail!("--train-lstm-ae trains from flown episodes: drop --lstm-model / --input");
    }
    Ok(())
}

/// `--train-lstm-ae FILE`: fly nominal episodes with the shipped agent on
/// the calibration seeds, train the LSTM autoencoder on their q, write FILE
/// and print the metadata as JSON.
fn train_lstm_ae(a: &DetectArgs, out: &std::path::Path) -> anyhow::Result<()> {
    let p = &a.params;
    let d = LstmAeConfig::default();
    let cfg = LstmAeConfig {
        window: p.window.unwrap_or(d.window),
        hidden: p.hidden.unwrap_or(d.hidden),
        epochs: p.epochs.unwrap_or(d.epochs),
        k_sigma: p.k_sigma.unwrap_or(d.k_sigma),
        seed: p.seed.unwrap_or(d.seed),
        ..d
    };
    let episodes = p.episodes.unwrap_or(50);
    if episodes < 2 {
        bail!("--episodes {episodes}: need at least 2 (training and held out)");
    }
    let model = Model::shipped().context("the shipped agent")?;
    let scenario = Scenario::paper().context("the embedded paper scenario")?;
    let mut series = Vec::new();
    for j in 0..episodes {
        let seed = CALIBRATION_SEED_BASE + j;
        let rec = fly_episode(&model, &scenario, None, seed)
            .with_context(|| format!("nominal episode (world seed {seed})"))?;
        series.push(rec.q);
    }
    let provenance = format!(
        "driftguard detect --detector lstm-ae --train-lstm-ae {} --episodes {episodes} \
         --window {} --hidden {} --epochs {} --k-sigma {} --seed {} \
         (shipped agent, paper scenario, nominal world seeds {}..{})",
        out.display(),
        cfg.window,
        cfg.hidden,
        cfg.epochs,
        cfg.k_sigma,
        cfg.seed,
        CALIBRATION_SEED_BASE,
        CALIBRATION_SEED_BASE + episodes
    );
    let ae = LstmAe::train(&series, cfg, &provenance).map_err(|e| match e {
        LstmAeError::Setting { name, reason } => anyhow::anyhow!("--{name}: {reason}"),
        other => anyhow::anyhow!(other),
    })?;
    let bytes = ae.to_bytes()?;
    std::fs::write(out, bytes)
        .with_context(|| format!("--train-lstm-ae {}: cannot write", out.display()))?;
    println!("{}", serde_json::to_string_pretty(ae.meta())?);
    Ok(())
}

fn run_bocpd<M: ConjugateModel>(
    model: M,
    a: &DetectArgs,
    xs: &[f64],
    out: &mut impl Write,
) -> anyhow::Result<()> {
    let defaults = BocpdConfig::default();
    let cfg = BocpdConfig {
        hazard: need(a.params.hazard, "hazard", a.detector)?,
        tau: a.params.tau.unwrap_or(defaults.tau),
        warmup: a.params.warmup.unwrap_or(defaults.warmup),
        prune: a.params.prune.unwrap_or(defaults.prune),
        max_support: None,
        horizon: defaults.horizon,
    };
    let mut d = Bocpd::new(model, cfg).map_err(flag_error)?;
    let mut post = match &a.params.posterior {
        Some(p) => {
            let f = std::fs::File::create(p)
                .with_context(|| format!("--posterior {}: cannot create", p.display()))?;
            let mut w = BufWriter::new(f);
            writeln!(w, "t,run_length,log_prob")?;
            Some((w, p))
        }
        None => None,
    };
    writeln!(out, "t,x,map_run_length,alarm")?;
    for (i, &x) in xs.iter().enumerate() {
        let t = i + 1;
        let map = d
            .observe(x)
            .with_context(|| format!("row {t}: value {x} has zero density under every run"))?;
        let alarm = d.steps() > cfg.warmup && map <= cfg.tau;
        writeln!(out, "{t},{x},{map},{}", u8::from(alarm))?;
        if let Some((w, _)) = post.as_mut() {
            for (l, lp) in d.posterior() {
                writeln!(w, "{t},{l},{lp}")?;
            }
        }
    }
    if let Some((mut w, p)) = post {
        w.flush()
            .with_context(|| format!("--posterior {}: cannot write", p.display()))?;
    }
    Ok(())
}

/// Split one CSV record into cells: `,` separates, `"…"` quotes (with `""`
/// for a literal quote). Returns `None` on an unterminated quote.
fn split_record(line: &str) -> Option<Vec<String>> {
    let mut cells = Vec::new();
    let mut cur = String::new();
    let mut chars = line.chars().peekable();
    let mut in_quotes = false;
    while let Some(c) = chars.next() {
        if in_quotes {
            if c == '"' {
                if chars.peek() == Some(&'"') {
                    cur.push('"');
                    chars.next();
                } else {
                    in_quotes = false;
                }
            } else {
                cur.push(c);
            }
        } else if c == '"' {
            in_quotes = true;
        } else if c == ',' {
            cells.push(std::mem::take(&mut cur));
        } else {
            cur.push(c);
        }
    }
    if in_quotes {
        return None;
    }
    cells.push(cur);
    Some(cells)
}

/// Read the named column of a CSV text as finite numbers.
fn read_column(text: &str, column: &str) -> anyhow::Result<Vec<f64>> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.strip_suffix('\r').unwrap_or(l)))
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((hline, header)) = lines.next() else {
        bail!("input is empty: expected a header row naming column '{column}'");
    };
    let header = split_record(header.strip_prefix('\u{feff}').unwrap_or(header))
        .with_context(|| format!("header (line {hline}): unterminated quote"))?;
    let names: Vec<&str> = header.iter().map(|h| h.trim()).collect();
    let mut found = names.iter().enumerate().filter(|(_, n)| **n == column);
    let Some((col, _)) = found.next() else {
        bail!(
            "--column {column}: no such column in the header (columns: {})",
            names.join(", ")
        );
    };
    if found.next().is_some() {
        bail!("--column {column}: the header names this column more than once");
    }
    let mut xs = Vec::new();
    for (line_no, line) in lines {
        let t = xs.len() + 1;
        let cells = split_record(line)
            .with_context(|| format!("row {t} (line {line_no}): unterminated quote"))?;
        let Some(cell) = cells.get(col) else {
            bail!(
                "row {t} (line {line_no}): {} cells, but column '{column}' is cell {}",
                cells.len(),
                col + 1
            );
        };
        let cell = cell.trim();
        if cell.is_empty() {
            bail!("row {t} (line {line_no}): column '{column}' is empty");
        }
        let x: f64 = cell.parse().map_err(|_| {
            anyhow::anyhow!("row {t} (line {line_no}): column '{column}': '{cell}' is not a number")
        })?;
        if !x.is_finite() {
            bail!("row {t} (line {line_no}): column '{column}': '{cell}' is not finite");
        }
        xs.push(x);
    }
    if xs.is_empty() {
        bail!("input has a header but no data rows");
    }
    Ok(xs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_quoted_cells() {
        assert_eq!(
            split_record(r#"a,"b,c","d""e",,f"#).unwrap(),
            vec!["a", "b,c", "d\"e", "", "f"]
        );
        assert!(split_record(r#"a,"b"#).is_none());
    }

    #[test]
    fn reads_a_column() {
        let xs = read_column("t,\"x\"\r\n1,2.5\n\n2,\"-1e-3\"\n", "x").unwrap();
        assert_eq!(xs, vec![2.5, -1e-3]);
        assert!(read_column("", "x").is_err());
        assert!(read_column("x\n", "x").is_err());
        assert!(read_column("a\n1\n", "x").is_err());
        assert!(read_column("x\nNaN\n", "x").is_err());
        assert!(read_column("x\ninf\n", "x").is_err());
        assert!(read_column("x,x\n1,2\n", "x").is_err());
        assert!(read_column("a,x\n1\n", "x").is_err());
    }
}
