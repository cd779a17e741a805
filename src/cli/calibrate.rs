//! `driftguard calibrate --model DIR`: measure and tune the detectors that need
//! per-model parameters (`bocpd_dq`; `ins` with its aided filter's GNSS R) on nominal
//! and attacked flights of the model's calibration seeds only, and write them into `DIR/model.json` as its `detectors`
//! table (the rest of the file is kept as it is). The monitor, `replay` and
//! `rehearse` build their detectors from that table; `eval` runs the same
//! `bocpd_dq` calibration itself and says so if the table differs from it, and takes
//! `ins` from the table (its grid flies every R: too slow to repeat per run).

use std::path::PathBuf;

use super::train::load_scenario;
use crate::agent::Model;
use crate::eval::pipeline;

/// Arguments of `driftguard calibrate`.
#[derive(Debug, Clone, clap::Args)]
pub struct CalibrateArgs {
    /// Model directory (model.json + safetensors); its model.json is rewritten with
    /// the `detectors` table.
    #[arg(
        long,
        value_name = "DIR",
        required_unless_present = "logs",
        conflicts_with = "logs"
    )]
    pub model: Option<PathBuf>,
    /// Fit a vehicle profile to this folder of the vehicle's own nominal flight logs
    /// (.bin, .ulg) instead (`docs/profiles.md`).
    #[command(flatten)]
    pub logs: super::calibrate_logs::LogsArgs,
    /// Scenario file (default: the embedded scenario).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Nominal calibration flights.
    #[arg(long, default_value_t = 200)]
    pub calibration_flights: usize,
    /// Attacked calibration flights (same seeds) for the tuning.
    #[arg(long, default_value_t = 50)]
    pub calibration_attacked: usize,
    /// The attack of the attacked calibration flights.
    #[arg(long, default_value = "drift")]
    pub attack: String,
    /// Nominal missions (per R of its grid) on which `ins`'s zero-false-alarm rule is
    /// checked, at least `--calibration-flights`, with one nominal 100 s hover per 8 of
    /// them. N flights with no alarm bound the rate per flight to 3/N (95 %): the
    /// default is what a table to fly with needs; fewer make a quick trial table
    /// (the README test's).
    #[arg(long, default_value_t = pipeline::INS_FALSE_ALARM_FLIGHTS)]
    pub ins_false_alarm_flights: usize,
}

impl CalibrateArgs {
    /// The command line that reproduces this run (recorded in the table). A path is
    /// recorded as given when it is relative (`fixtures/model` from a clone); an
    /// absolute one (`/tmp/cal_d`) is a detail of the machine that calibrated and is
    /// recorded as its placeholder (`DIR`, `FILE`), so a committed model names no
    /// directory of that machine.
    fn command(&self) -> String {
        let model = self.model.clone().unwrap_or_default();
        let mut c = format!(
            "driftguard calibrate --model {}",
            recorded_path(&model, "DIR")
        );
        if let Some(s) = &self.scenario {
            c.push_str(&format!(" --scenario {}", recorded_path(s, "FILE")));
        }
        if self.calibration_flights != 200 {
            c.push_str(&format!(
                " --calibration-flights {}",
                self.calibration_flights
            ));
        }
        if self.calibration_attacked != 50 {
            c.push_str(&format!(
                " --calibration-attacked {}",
                self.calibration_attacked
            ));
        }
        if self.attack != "drift" {
            c.push_str(&format!(" --attack {}", self.attack));
        }
        if self.ins_false_alarm_flights != pipeline::INS_FALSE_ALARM_FLIGHTS {
            c.push_str(&format!(
                " --ins-false-alarm-flights {}",
                self.ins_false_alarm_flights
            ));
        }
        c
    }
}

/// `path` as given when relative, else `placeholder` (also for an empty path).
pub(super) fn recorded_path(path: &std::path::Path, placeholder: &str) -> String {
    if path.as_os_str().is_empty() || path.has_root() {
        placeholder.to_owned()
    } else {
        path.display().to_string()
    }
}

/// Run `driftguard calibrate`.
///
/// # Errors
/// A model without its nominal calibration, a bad flag, a failing flight, or
/// model.json that cannot be written.
pub fn run(args: CalibrateArgs) -> anyhow::Result<()> {
    let Some(model_dir) = args.model.clone() else {
        return super::calibrate_logs::run(&args.logs);
    };
    if args.calibration_flights == 0 || args.calibration_attacked == 0 {
        anyhow::bail!("--calibration-flights and --calibration-attacked must be at least 1");
    }
    let scenario = load_scenario(args.scenario.as_ref())?;
    let mut model = Model::load(&model_dir)?;
    let (table, ins_tuning) = pipeline::calibrate_model(
        &scenario,
        &model,
        &args.attack,
        args.calibration_flights,
        args.calibration_attacked,
        args.ins_false_alarm_flights,
        args.command(),
    )?;
    let p = table.bocpd_dq;
    println!(
        "bocpd_dq: mu0 {} sigma0 {} obs_var_scale {} hazard {} tau {} warmup {} ({} nominal + {} attacked calibration flights from seed {})",
        p.mu0,
        p.sigma0,
        p.obs_var_scale,
        p.hazard,
        p.tau,
        p.warmup,
        table.nominal_flights,
        table.attacked_flights,
        table.seed_base
    );
    println!(
        "ins grid (R horizontal/vertical m, hazard, obs_var/var, var0/var, nominal flights alarmed, attacked alarmed before onset, detected, median delay ticks):"
    );
    for (r, (h, v, t)) in ins_tuning.per_r.iter().enumerate() {
        println!("  R {h}/{v}: nominal mu0 {} sigma0 {}", t.mu0, t.sigma0);
        for (i, tr) in t.trials.iter().enumerate() {
            let chosen = r == ins_tuning.chosen_r && i == t.chosen;
            println!(
                "  | {h} | {v} | {} | {} | {} | {} | {} | {}/{} | {} |{}",
                tr.hazard,
                tr.obs_var_scale,
                tr.prior_var_scale,
                tr.nominal_false_alarm_flights,
                tr.attacked_false_alarms,
                tr.detected,
                t.attacked_flights,
                tr.median_delay_steps
                    .map_or("-".to_owned(), |d| format!("{d}")),
                if chosen { " chosen" } else { "" }
            );
        }
    }
    if let Some(p) = &table.ins {
        println!(
            "ins: mu0 {} sigma0 {} obs_var_scale {} prior_var_scale {} hazard {} tau {} warmup {} gnss_r {} m / {} m",
            p.mu0,
            p.sigma0,
            p.obs_var_scale,
            p.prior_var_scale,
            p.hazard,
            p.tau,
            p.warmup,
            p.gnss_r_horizontal_m,
            p.gnss_r_vertical_m
        );
    }
    model.meta.detectors = Some(table);
    model.save_meta(&model_dir)?;
    println!("wrote {}", model_dir.join("model.json").display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::recorded_path;

    #[test]
    fn the_shipped_model_and_profile_record_no_machine_local_path() {
        let model = crate::agent::Model::shipped().unwrap();
        let table = model.meta.detectors.unwrap();
        assert_eq!(table.command, "driftguard calibrate --model fixtures/model");
        let profile: serde_json::Value =
            serde_json::from_str(include_str!("../../fixtures/profiles/real.json")).unwrap();
        let command = profile["calibration"]["command"].as_str().unwrap();
        for c in [model.meta.command.as_str(), table.command.as_str(), command] {
            assert!(
                c.split_whitespace().all(|w| !w.starts_with('/')),
                "an absolute path in {c:?}"
            );
        }
    }

    #[test]
    fn a_recorded_command_names_no_machine_local_directory() {
        assert_eq!(
            recorded_path(Path::new("fixtures/model"), "DIR"),
            "fixtures/model"
        );
        assert_eq!(recorded_path(Path::new("./m"), "DIR"), "./m");
        assert_eq!(recorded_path(Path::new("/tmp/cal_d"), "DIR"), "DIR");
        assert_eq!(
            recorded_path(Path::new("../shared/data/reallogs"), "DIR"),
            "../shared/data/reallogs"
        );
        assert_eq!(recorded_path(Path::new(""), "DIR"), "DIR");
    }
}
