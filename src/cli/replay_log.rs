//! `driftguard replay FILE.bin|FILE.ulg`: an autopilot's own flight log (ArduPilot
//! DataFlash, PX4 ULog) read into the link's vocabulary ([`crate::logs`]) and run
//! through the same door, core, brain and decision log as a live link
//! ([`crate::daemon::Core::on_telemetry`], over the log's timeline: what the autopilot
//! would have streamed). `--import-counts` prints what the reader saw as one JSON
//! object (`scripts/logs_crosscheck.py` compares it with pymavlink and pyulog);
//! `--export-tlog` writes the timeline as the tlog a ground station would have
//! recorded, so the live path can be run on the same data.
//!
//! A flight log is replayed in watch mode unless `--mode` says otherwise (the
//! autopilot flew it, not the companion), passively (nothing can be asked of a log).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context as _;

use super::replay::ReplayArgs;
use crate::logs::{ImportCounts, ImportedLog};

/// Whether `path` is a flight log (by its first bytes, else by its extension), to be
/// read by [`crate::logs`] rather than as a tlog.
#[must_use]
pub fn is_flight_log(path: &Path) -> bool {
    let mut head = [0u8; 16];
    let n = std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read(&mut f, &mut head))
        .unwrap_or(0);
    if crate::logs::sniff(head.get(..n).unwrap_or_default()).is_some() {
        return true;
    }
    matches!(
        path.extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref(),
        Some("bin" | "ulg")
    )
}

/// Run `driftguard replay` on a flight log.
///
/// # Errors
/// When the file cannot be read or is no readable log (naming the format seen), or an
/// output cannot be written.
pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    let log = crate::logs::open(&args.file).with_context(|| args.file.display().to_string())?;
    if args.import_counts {
        println!("{}", counts_json(&args.file, &log));
        return Ok(());
    }
    print!("{}", report(&args.file, &log));
    let timeline = log.timeline();
    if let Some(path) = &args.export_tlog {
        let file = std::fs::File::create(path)
            .with_context(|| format!("--export-tlog {}", path.display()))?;
        let counts = crate::link::export::write_tlog(
            &timeline,
            crate::logs::timeline::LOG_SYSTEM_ID,
            std::io::BufWriter::new(file),
        )
        .with_context(|| format!("--export-tlog {}", path.display()))?;
        println!(
            "exported {} MAVLink frames to {} ({} records not written)",
            counts.frames,
            path.display(),
            counts.not_written
        );
    }
    if let Some(path) = &args.decision_log {
        let line = decisions(args, timeline, path)?;
        println!("{line}");
    }
    if args.attack.is_some() || args.plot.is_some() || args.json.is_some() || args.trace.is_some() {
        let (brain_cfg, core_cfg) = configs(args)?;
        let name = file_name(&args.file);
        let attack = args.attack.map(|kind| log_attack(args, kind));
        let mut runs = vec![run_log_traced(&name, &log, &brain_cfg, &core_cfg, None)?];
        if let Some((label, a)) = &attack {
            runs.push(run_log_traced(
                &name,
                &log,
                &brain_cfg,
                &core_cfg,
                Some((label, a)),
            )?);
        }
        print!("{}", crate::eval::reallogs::table(&runs));
        if let (Some(path), Some(run)) = (&args.plot, runs.last()) {
            crate::eval::flight_plot::draw(path, run, nominal_band(args))
                .with_context(|| format!("--plot {}", path.display()))?;
            println!("picture of the {} run: {}", run.attack, path.display());
        }
        if let Some(path) = &args.json {
            write_json(path, &runs)?;
        }
        if let (Some(path), Some(run)) = (&args.trace, runs.last()) {
            std::fs::write(path, trace_csv(run))
                .with_context(|| format!("--trace {}", path.display()))?;
        }
    }
    Ok(())
}

/// A run's ticks as CSV (`--trace`).
fn trace_csv(run: &crate::eval::reallogs::LogRun) -> String {
    use std::fmt::Write as _;
    let mut out = String::from("t_s,available,statistic,gnss_minus_inertial_m,part\n");
    let opt = |v: Option<f64>| v.map_or_else(String::new, |x| format!("{x:.4}"));
    for p in &run.trace {
        let t = (p.t_us as f64 - run.first_fix_us as f64) * 1e-6;
        let _ = writeln!(
            out,
            "{t:.3},{},{},{},{}",
            u8::from(p.available),
            opt(p.statistic),
            opt(p.gnss_minus_inertial_m),
            p.part
        );
    }
    out
}

/// The `ins` statistic's calibrated level: the vehicle profile's, else the model's table's.
fn nominal_band(args: &ReplayArgs) -> Option<crate::eval::flight_plot::NominalBand> {
    let ins = match args.vehicle_profile().ok()? {
        Some(p) => p.ins,
        None => {
            let model = match &args.model {
                Some(dir) => crate::agent::model::Model::load(dir).ok()?,
                None => crate::agent::model::Model::shipped().ok()?,
            };
            *model.meta.detectors.as_ref()?.ins.as_ref()?
        }
    };
    let width = 3.0 * ins.obs_var_scale.sqrt() * ins.sigma0;
    // A profile's detector watches ln(s + offset): its band, back in s.
    Some(match ins.log_offset {
        Some(o) => {
            let mu0 = ins.mu0.exp() - o;
            crate::eval::flight_plot::NominalBand {
                mu0,
                half_width: (ins.mu0 + width).exp() - o - mu0,
            }
        }
        None => crate::eval::flight_plot::NominalBand {
            mu0: ins.mu0,
            half_width: width,
        },
    })
}

use crate::eval::reallogs::{BatchAttack, run_log_traced};
use driftguard_sitl::gnss::spoofer::AttackKind;

fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// The brain's and the core's configuration (watch mode unless `--mode`).
fn configs(
    args: &ReplayArgs,
) -> anyhow::Result<(crate::daemon::BrainConfig, crate::daemon::CoreConfig)> {
    use crate::config::{MonitorConfig, Overrides};
    let overrides = Overrides {
        mode: Some(args.mode.clone().unwrap_or_else(|| "watch".to_owned())),
        response: args.response.clone(),
        model_dir: args.model.clone(),
        target_system: args.target_system,
        profile: args.profile.clone(),
        ..Overrides::default()
    };
    let cfg = MonitorConfig::load(args.config.as_deref(), &overrides)?;
    Ok((
        super::monitor::brain_config(&cfg),
        super::monitor::core_config(&cfg),
    ))
}

/// The attack `kind` with the command line's sizes, and its label.
fn log_attack(args: &ReplayArgs, kind: AttackKind) -> BatchAttack {
    crate::eval::reallogs::labelled_attack(kind, args.drag, args.jump, args.ramp, args.onset)
}

fn write_json(path: &Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("--json {}", path.display()))
}

/// `driftguard replay DIR`: every flight log of the folder, nominal and under the
/// attacks (`--attack`, or const-velocity 1, 2 and 5 m/s and a 50 m jump), as a table
/// of runs and a summary per attack; `--json` writes both.
///
/// # Errors
/// When the folder cannot be read or the configuration is bad.
pub fn run_batch(args: &ReplayArgs) -> anyhow::Result<()> {
    let paths = crate::eval::reallogs::logs_in(&args.file)
        .with_context(|| args.file.display().to_string())?;
    if paths.is_empty() {
        anyhow::bail!(
            "{}: no flight log (.bin, .ulg) in the folder",
            args.file.display()
        );
    }
    let (brain_cfg, core_cfg) = configs(args)?;
    let attacks: Vec<BatchAttack> = match args.attack {
        Some(kind) => vec![log_attack(args, kind)],
        None => {
            let mut v: Vec<BatchAttack> = [1.0, 2.0, 5.0]
                .into_iter()
                .map(|drag| {
                    log_attack(
                        &ReplayArgs {
                            drag,
                            ..args.clone()
                        },
                        AttackKind::ConstVelocity,
                    )
                })
                .collect();
            v.push(log_attack(
                &ReplayArgs {
                    jump: 50.0,
                    ..args.clone()
                },
                AttackKind::Jump,
            ));
            v
        }
    };
    let report = crate::eval::reallogs::batch(&paths, &brain_cfg, &core_cfg, &attacks, args.window);
    print!("{}", crate::eval::reallogs::table(&report.runs));
    println!();
    print!("{}", crate::eval::reallogs::summary_table(&report));
    for (what, why) in &report.skipped {
        println!("not run: {what}: {why}");
    }
    if let Some(path) = &args.json {
        write_json(path, &report)?;
    }
    Ok(())
}

/// The monitor's core over `timeline`, writing the decision log to `path`.
///
/// # Errors
/// Bad config/model (naming the key), or the decision log cannot be written.
pub fn decisions(
    args: &ReplayArgs,
    timeline: Vec<crate::link::vocab::TimedTelemetry>,
    path: &Path,
) -> anyhow::Result<String> {
    let mut source = crate::link::replay::TimelineSource::new(timeline);
    let args = ReplayArgs {
        mode: Some(args.mode.clone().unwrap_or_else(|| "watch".to_owned())),
        ..args.clone()
    };
    super::replay::replay_source_decisions(&args, path, &mut source, true)
}

fn counts_json(path: &Path, log: &ImportedLog) -> String {
    let c: &ImportCounts = &log.counts;
    let instances: serde_json::Map<String, serde_json::Value> = c
        .instances
        .iter()
        .map(|(k, m)| {
            let per: serde_json::Map<String, serde_json::Value> = m
                .iter()
                .map(|(i, n)| (i.to_string(), (*n).into()))
                .collect();
            (k.clone(), per.into())
        })
        .collect();
    serde_json::json!({
        "file": path.display().to_string(),
        "format": log.format.name(),
        "firmware": log.firmware,
        "records": c.records,
        "instances": instances,
        "primary": {
            "imu": log.imu.len(),
            "gnss": log.gnss.len(),
            "attitude": log.attitude.len(),
            "baro": log.baro.len(),
            "global": log.global.len(),
        },
        "skipped_bytes": c.skipped_bytes,
        "unknown_type": c.unknown_type,
        "bad_records": c.bad_records,
        "rejected_values": c.rejected_values,
        "truncated": c.truncated,
    })
    .to_string()
}

/// Median interval of a time series as a rate (Hz), 0 with fewer than two samples.
fn rate_hz(times_us: impl Iterator<Item = u64>) -> f64 {
    let t: Vec<u64> = times_us.collect();
    let mut dt: Vec<u64> = t
        .windows(2)
        .filter_map(|w| w[1].checked_sub(w[0]))
        .collect();
    if dt.is_empty() {
        return 0.0;
    }
    dt.sort_unstable();
    let m = dt[dt.len() / 2];
    if m == 0 { 0.0 } else { 1e6 / m as f64 }
}

/// The human-readable import report.
#[must_use]
pub fn report(path: &Path, log: &ImportedLog) -> String {
    let mut out = String::new();
    let c = &log.counts;
    let _ = writeln!(
        out,
        "replay {} ({} log{})",
        path.display(),
        log.format.name(),
        log.firmware
            .as_deref()
            .map_or_else(String::new, |f| format!(", {f}"))
    );
    let n = |k: &str| c.records.get(k).copied().unwrap_or(0);
    let _ = writeln!(
        out,
        "records (all instances): imu {}, gnss {}, attitude {}, baro {}, global position {}",
        n("imu"),
        n("gnss"),
        n("attitude"),
        n("baro"),
        n("global")
    );
    let _ = writeln!(
        out,
        "primary instance: imu {} at {:.0} Hz, gnss {} at {:.1} Hz, attitude {} at {:.0} Hz, baro {} at {:.0} Hz",
        log.imu.len(),
        rate_hz(log.imu.iter().map(|r| r.time_us.as_us())),
        log.gnss.len(),
        rate_hz(log.gnss.iter().map(|r| r.time_us.as_us())),
        log.attitude.len(),
        rate_hz(log.attitude.iter().map(|r| r.time_us.as_us())),
        log.baro.len(),
        rate_hz(log.baro.iter().map(|r| r.time_us.as_us())),
    );
    let _ = writeln!(
        out,
        "global position (the autopilot's fused estimate): {} at {:.1} Hz",
        log.global.len(),
        rate_hz(log.global.iter().map(|r| r.time_us)),
    );
    let fixes_3d = log.gnss.iter().filter(|f| f.fix_type.is_3d()).count();
    let _ = writeln!(
        out,
        "gnss: {fixes_3d} 3-D fixes over {:.1} s; modes {}; arming changes {}; origin {}",
        log.fix_span_s(),
        log.modes.len(),
        log.armed.len(),
        log.origin.map_or_else(
            || "none (home = the first 3-D fix)".to_owned(),
            |o| format!("{:.7}, {:.7}, {:.1} m", o.lat_deg, o.lon_deg, o.alt_msl_m)
        )
    );
    let _ = writeln!(
        out,
        "damage: {} bytes skipped, {} records of unknown type, {} bad records, {} values rejected{}",
        c.skipped_bytes,
        c.unknown_type,
        c.bad_records,
        c.rejected_values,
        if c.truncated {
            "; the file ends inside a record"
        } else {
            ""
        }
    );
    out
}
