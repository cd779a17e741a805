//! `driftguard calibrate --logs DIR`: fit a vehicle profile to the vehicle's own
//! nominal flight logs ([`crate::eval::profile_fit`]) and write it where `monitor
//! --profile`, `replay --profile` and `rehearse --profile` load it.

use std::path::PathBuf;

use anyhow::Context as _;
use driftguard_sitl::gnss::spoofer::AttackKind;

use crate::eval::profile_fit::{self, DetectorGrid, FitOptions};
use crate::eval::reallogs::{BatchAttack, labelled_attack};

/// The options of `calibrate --logs`.
#[derive(Debug, Clone, clap::Args)]
pub struct LogsArgs {
    /// The folder of nominal flight logs (.bin, .ulg) to fit on.
    #[arg(long, value_name = "DIR")]
    pub logs: Option<PathBuf>,
    /// Where to write the profile.
    #[arg(
        long,
        value_name = "FILE",
        default_value = "vehicle-profile.json",
        requires = "logs"
    )]
    pub out: PathBuf,
    /// Leave this log out (a flight with a known GNSS fault is not nominal);
    /// repeatable.
    #[arg(long, value_name = "NAME", requires = "logs")]
    pub exclude: Vec<String>,
    /// Hold out every n-th log (by name) from the fit of μ0, σ0 for the
    /// false-alarm rule (0: none).
    #[arg(long, value_name = "N", default_value_t = 3, requires = "logs")]
    pub hold_out_every: usize,
    /// The profile's name (default: the folder's name).
    #[arg(long, requires = "logs")]
    pub name: Option<String>,
    /// The attacks' onset, s after each log's first 3-D fix.
    #[arg(long, value_name = "S", default_value_t = 45.0, requires = "logs")]
    pub onset: f64,
    /// Detection window after the onset, s.
    #[arg(long, value_name = "S", default_value_t = 15.0, requires = "logs")]
    pub window: f64,
    /// The noise grid: `full` (48 candidates) or `small` (4: a quick trial
    /// profile, the tests').
    #[arg(
        long,
        value_name = "full|small",
        default_value = "full",
        requires = "logs"
    )]
    pub grid: String,
    /// Also write every candidate's score as JSON here.
    #[arg(long, value_name = "FILE", requires = "logs")]
    pub scores: Option<PathBuf>,
}

impl LogsArgs {
    /// The command line that reproduces this fit (recorded in the profile; an
    /// absolute folder is recorded as `DIR`, as `calibrate --model` does).
    fn command(&self, dir: &std::path::Path) -> String {
        let mut c = format!(
            "driftguard calibrate --logs {}",
            super::calibrate::recorded_path(dir, "DIR")
        );
        for e in &self.exclude {
            c.push_str(&format!(" --exclude {e}"));
        }
        if self.hold_out_every != 3 {
            c.push_str(&format!(" --hold-out-every {}", self.hold_out_every));
        }
        if let Some(n) = &self.name {
            c.push_str(&format!(" --name {n}"));
        }
        if self.onset != 45.0 {
            c.push_str(&format!(" --onset {}", self.onset));
        }
        if self.window != 15.0 {
            c.push_str(&format!(" --window {}", self.window));
        }
        if self.grid != "full" {
            c.push_str(&format!(" --grid {}", self.grid));
        }
        c
    }
}

/// The attacks of the detection objective: const-velocity 2 and 5 m/s and a 50 m
/// jump at `onset_s`.
#[must_use]
pub fn fit_attacks(onset_s: f64) -> Vec<BatchAttack> {
    vec![
        labelled_attack(AttackKind::ConstVelocity, 2.0, 50.0, 0.05, onset_s),
        labelled_attack(AttackKind::ConstVelocity, 5.0, 50.0, 0.05, onset_s),
        labelled_attack(AttackKind::Jump, 2.0, 50.0, 0.05, onset_s),
    ]
}

/// Run `calibrate --logs`.
///
/// # Errors
/// An unreadable folder, too few logs, a failing run, or a profile that cannot be
/// written.
pub fn run(args: &LogsArgs) -> anyhow::Result<()> {
    let Some(dir) = &args.logs else {
        anyhow::bail!("calibrate: give --model DIR or --logs DIR");
    };
    let paths: Vec<PathBuf> = crate::eval::reallogs::logs_in(dir)
        .with_context(|| dir.display().to_string())?
        .into_iter()
        .filter(|p| {
            let name = p.file_name().map(|n| n.to_string_lossy().into_owned());
            !name.is_some_and(|n| args.exclude.contains(&n))
        })
        .collect();
    let (logs, unreadable) = profile_fit::open_logs(&paths);
    for (name, why) in &unreadable {
        println!("not used: {name}: {why}");
    }
    let grid = match args.grid.as_str() {
        "full" => profile_fit::noise_grid(),
        "small" => vec![
            profile_fit::candidate(0.2, 1.0, 1.5, 0.2, 8.0).with_window(4.0),
            profile_fit::candidate(0.4, 4.0, 3.0, 0.5, 16.0).with_window(4.0),
            profile_fit::candidate(0.2, 1.0, 1.5, 0.2, 8.0),
            profile_fit::candidate(0.4, 4.0, 3.0, 0.5, 16.0),
        ],
        g => anyhow::bail!("--grid {g}: expected full or small"),
    };
    let name = args.name.clone().unwrap_or_else(|| {
        dir.file_name().map_or_else(
            || "vehicle".to_owned(),
            |n| n.to_string_lossy().into_owned(),
        )
    });
    let opts = FitOptions {
        grid,
        detector: DetectorGrid::default(),
        attacks: fit_attacks(args.onset),
        window_s: args.window,
        hold_out_every: args.hold_out_every,
        command: args.command(dir),
        name,
    };
    let overrides = crate::config::Overrides {
        mode: Some("watch".to_owned()),
        ..crate::config::Overrides::default()
    };
    let cfg = crate::config::MonitorConfig::load(None, &overrides)?;
    let brain = super::monitor::brain_config(&cfg);
    let core = super::monitor::core_config(&cfg);
    let fit = profile_fit::fit(&logs, &brain, &core, &opts)?;
    print!("{}", profile_fit::report(&fit, &opts));
    std::fs::write(&args.out, fit.profile.to_json()?)
        .with_context(|| format!("--out {}", args.out.display()))?;
    if let Some(p) = &args.scores {
        let text = serde_json::to_string_pretty(&fit.scores)? + "\n";
        std::fs::write(p, text).with_context(|| format!("--scores {}", p.display()))?;
    }
    println!("wrote {}", args.out.display());
    Ok(())
}
