//! Tuning on calibration seeds only: the beyond-the-paper `bocpd_dq`
//! (BOCPD on Δq_t) picks its hazard H and observation-variance inflation c
//! (obs_var = c·σ0², prior var0 = σ0²) from a small grid, judged on
//! nominal and attacked flights of the CALIBRATION range. The test range
//! is never seen here; the grid and every trial are reported.
//!
//! Offline replay is exact: the tick feeds Δq (NaN on its first processed
//! tick, which the detector skips) through the same [`Detector::update`],
//! so running the detector over a recorded Δq series gives the alarms the
//! tick would give.

use serde::{Deserialize, Serialize};

use crate::detect::bocpd::BocpdConfig;
use crate::detect::rising::window_for_tau as rising_window;
use crate::detect::{Bocpd, DetectError, Detector, GaussianKnownVariance, Rising, Sample};
use crate::monitor::{PAPER_HAZARD, PAPER_TAU, PAPER_WARMUP};

/// The grid of hazards.
pub const HAZARDS: [f64; 3] = [PAPER_HAZARD, 1e-3, 1e-4];
/// The grid of observation-variance inflations c.
pub const OBS_VAR_SCALES: [f64; 4] = [1.0, 2.0, 4.0, 8.0];
/// `ins`'s grid of observation-variance inflations c: [`OBS_VAR_SCALES`], 6 and 16
/// (on the 1 + 3 grid alone every false-alarm-free point sat at its edge, c = 8;
/// 6 because between the false-alarm-free c = 4 and c = 8 the attacked
/// calibration flights caught fall from 141 to 121 of 150).
pub const INS_OBS_VAR_SCALES: [f64; 6] = [1.0, 2.0, 4.0, 6.0, 8.0, 16.0];
/// `bocpd_dq`'s prior width on a segment's mean: var0 = σ0² only (the paper's).
pub const DQ_PRIOR_VAR_SCALES: [f64; 1] = [1.0];
/// `ins`'s grid of prior widths k on a segment's mean, var0 = k·σ0² (a drag moves
/// the statistic by several σ0, which a prior of σ0² finds unlikely).
pub const INS_PRIOR_VAR_SCALES: [f64; 3] = [1.0, 4.0, 16.0];
/// `ins`'s grid of the aided filter's GNSS measurement 1σ, horizontal, m; the
/// vertical is [`INS_R_VERTICAL_RATIO`] times it. Each value gives its own
/// statistic, so each is flown on the calibration seeds.
pub const INS_R_HORIZONTAL_M: [f64; 4] = [0.5, 1.0, 2.0, 3.0];
/// Vertical / horizontal aiding 1σ (the GNSS vertical error is the larger).
pub const INS_R_VERTICAL_RATIO: f64 = 4.0;

/// One grid point and how it did on the calibration flights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    /// Hazard H.
    pub hazard: f64,
    /// c in obs_var = c·σ0².
    pub obs_var_scale: f64,
    /// k in var0 = k·σ0² (the prior on a segment's mean).
    #[serde(default = "one")]
    pub prior_var_scale: f64,
    /// Nominal calibration flights with an alarm.
    pub nominal_false_alarm_flights: usize,
    /// Attacked calibration flights alarmed before the onset.
    pub attacked_false_alarms: usize,
    /// Attacked calibration flights detected (alarm at/after onset).
    pub detected: usize,
    /// Median delay (ticks) over detected flights.
    pub median_delay_steps: Option<f64>,
}

fn one() -> f64 {
    1.0
}

/// The chosen configuration and the whole grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tuning {
    /// μ0 of the nominal signal.
    pub mu0: f64,
    /// σ0 of the nominal signal.
    pub sigma0: f64,
    /// Nominal calibration flights.
    pub nominal_flights: usize,
    /// Attacked calibration flights.
    pub attacked_flights: usize,
    /// Index of the chosen trial.
    pub chosen: usize,
    /// Every grid point.
    pub trials: Vec<Trial>,
}

impl Tuning {
    /// The chosen trial.
    pub fn choice(&self) -> Option<&Trial> {
        self.trials.get(self.chosen)
    }
}

/// The BOCPD settings for a hazard (the paper's τ and warm-up).
pub fn bocpd_config(hazard: f64) -> BocpdConfig {
    BocpdConfig {
        hazard,
        tau: PAPER_TAU,
        warmup: PAPER_WARMUP,
        ..BocpdConfig::default()
    }
}

/// `ins`'s BOCPD warm-up, ticks: its statistic starts at 12 s (tick 60), so the
/// paper's 50 would blind it until tick 110, after the paper's onset (tick 100).
pub const INS_WARMUP: u64 = 20;

/// `ins`'s BOCPD settings for a hazard: the paper's τ, warm-up [`INS_WARMUP`].
pub fn ins_bocpd_config(hazard: f64) -> BocpdConfig {
    BocpdConfig {
        warmup: INS_WARMUP,
        ..bocpd_config(hazard)
    }
}

/// What a detector watches of a recorded series: the series itself (`ins`, NaN
/// ticks skipped as the tick's detector skips them) or its increments (`bocpd_dq`:
/// tick t watches x_t − x_{t−1}; tick 0 gives none).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeriesKind {
    /// The values x_t.
    Levels,
    /// The increments x_t − x_{t−1}.
    Increments,
}

/// A grid: hazards × observation inflations c × prior widths k (in that nesting,
/// the first of each the preferred on ties), with the BOCPD's warm-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid<'a> {
    /// Hazards H.
    pub hazards: &'a [f64],
    /// c in obs_var = c·σ0².
    pub obs_var_scales: &'a [f64],
    /// k in var0 = k·σ0².
    pub prior_var_scales: &'a [f64],
    /// Ticks before an alarm.
    pub warmup: u64,
    /// Which series the detector watches.
    pub kind: SeriesKind,
    /// Alarm only on a rise above μ0 ([`crate::detect::Rising`]).
    pub rising: bool,
}

/// `bocpd_dq`'s grid: [`HAZARDS`] × [`OBS_VAR_SCALES`], var0 = σ0², the paper's
/// warm-up, on Δq.
pub const DQ_GRID: Grid<'static> = Grid {
    hazards: &HAZARDS,
    obs_var_scales: &OBS_VAR_SCALES,
    prior_var_scales: &DQ_PRIOR_VAR_SCALES,
    warmup: PAPER_WARMUP,
    kind: SeriesKind::Increments,
    rising: false,
};

/// `ins`'s grid (for one aiding R): [`HAZARDS`] × [`INS_OBS_VAR_SCALES`] ×
/// [`INS_PRIOR_VAR_SCALES`], warm-up [`INS_WARMUP`], on the statistic itself.
pub const INS_GRID: Grid<'static> = Grid {
    hazards: &HAZARDS,
    obs_var_scales: &INS_OBS_VAR_SCALES,
    prior_var_scales: &INS_PRIOR_VAR_SCALES,
    warmup: INS_WARMUP,
    kind: SeriesKind::Levels,
    // `ins` grows under every attack; a fall is never evidence of one.
    rising: true,
};

/// One BOCPD point: prior N(μ0, k·σ0²), observation variance c·σ0², hazard H.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// μ0.
    pub mu0: f64,
    /// σ0.
    pub sigma0: f64,
    /// c.
    pub obs_var_scale: f64,
    /// k.
    pub prior_var_scale: f64,
    /// H.
    pub hazard: f64,
    /// Warm-up, ticks.
    pub warmup: u64,
    /// Alarm only on a rise above μ0 ([`crate::detect::Rising`]).
    pub rising: bool,
}

/// The tick index of the first alarm of BOCPD at `p` over `xs` watched as `kind`.
///
/// # Errors
/// [`DetectError`] for invalid parameters.
pub fn first_alarm(xs: &[f64], kind: SeriesKind, p: &Point) -> Result<Option<usize>, DetectError> {
    let var = p.sigma0 * p.sigma0;
    let cfg = BocpdConfig {
        warmup: p.warmup,
        ..bocpd_config(p.hazard)
    };
    let inner = Bocpd::new(
        GaussianKnownVariance::new(p.mu0, p.prior_var_scale * var, p.obs_var_scale * var)?,
        cfg,
    )?;
    let mut d: Box<dyn Detector> = if p.rising {
        Box::new(Rising::new(inner, p.mu0, rising_window(cfg.tau)))
    } else {
        Box::new(inner)
    };
    for t in 0..xs.len() {
        let x = match kind {
            SeriesKind::Levels => xs[t],
            SeriesKind::Increments if t == 0 => continue,
            SeriesKind::Increments => xs[t] - xs[t - 1],
        };
        if d.update(&Sample::scalar(x)).alarm {
            return Ok(Some(t));
        }
    }
    Ok(None)
}

/// The choice rule: the fewest false alarms (nominal + pre-onset), then the most
/// detections, then the shortest median delay; ties keep the first (grid order).
/// `None` for no trials.
pub fn choose<'t>(trials: impl IntoIterator<Item = &'t Trial>) -> Option<usize> {
    let key = |t: &Trial| {
        (
            t.nominal_false_alarm_flights + t.attacked_false_alarms,
            usize::MAX - t.detected,
            t.median_delay_steps.unwrap_or(f64::INFINITY),
        )
    };
    let mut best: Option<(usize, (usize, usize, f64))> = None;
    for (i, t) in trials.into_iter().enumerate() {
        let (a, b, c) = key(t);
        let better = match best {
            None => true,
            Some((_, (a0, b0, c0))) => (a, b) < (a0, b0) || ((a, b) == (a0, b0) && c < c0),
        };
        if better {
            best = Some((i, (a, b, c)));
        }
    }
    best.map(|(i, _)| i)
}

/// The one grid search: every point of `grid` with the nominal μ0, σ0 of the
/// signal, judged on the `nominal` series and the `attacked` (series, onset tick)
/// of the calibration flights, chosen by [`choose`].
///
/// # Errors
/// [`DetectError`] for invalid statistics.
pub fn grid_search(
    grid: &Grid<'_>,
    mu0: f64,
    sigma0: f64,
    nominal: &[Vec<f64>],
    attacked: &[(Vec<f64>, Option<usize>)],
) -> Result<Tuning, DetectError> {
    let mut trials = Vec::new();
    for &hazard in grid.hazards {
        for &obs_var_scale in grid.obs_var_scales {
            for &prior_var_scale in grid.prior_var_scales {
                let p = Point {
                    mu0,
                    sigma0,
                    obs_var_scale,
                    prior_var_scale,
                    hazard,
                    warmup: grid.warmup,
                    rising: grid.rising,
                };
                let mut nominal_false = 0;
                for xs in nominal {
                    if first_alarm(xs, grid.kind, &p)?.is_some() {
                        nominal_false += 1;
                    }
                }
                let (mut early, mut detected, mut delays) = (0, 0, Vec::new());
                for (xs, onset) in attacked {
                    match (first_alarm(xs, grid.kind, &p)?, onset) {
                        (Some(a), Some(o)) if a >= *o => {
                            detected += 1;
                            delays.push((a - o) as f64);
                        }
                        (Some(_), _) => early += 1,
                        _ => {}
                    }
                }
                trials.push(Trial {
                    hazard,
                    obs_var_scale,
                    prior_var_scale,
                    nominal_false_alarm_flights: nominal_false,
                    attacked_false_alarms: early,
                    detected,
                    median_delay_steps: median(&mut delays),
                });
            }
        }
    }
    Ok(Tuning {
        mu0,
        sigma0,
        nominal_flights: nominal.len(),
        attacked_flights: attacked.len(),
        chosen: choose(&trials).unwrap_or(0),
        trials,
    })
}

fn median(xs: &mut [f64]) -> Option<f64> {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(xs[n / 2]),
        _ => Some(0.5 * (xs[n / 2 - 1] + xs[n / 2])),
    }
}

/// `ins`'s grid over the aided filter's R as well: one [`grid_search`] per R value
/// (each on the statistic flown with that R), and the R whose chosen trial wins
/// under [`choose`] (ties: the first R).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InsTuning {
    /// Per R: (horizontal 1σ m, vertical 1σ m, its grid search).
    pub per_r: Vec<(f64, f64, Tuning)>,
    /// Index into `per_r` of the chosen R.
    pub chosen_r: usize,
}

impl InsTuning {
    /// Choose among per-R grid searches.
    #[must_use]
    pub fn new(per_r: Vec<(f64, f64, Tuning)>) -> Self {
        let chosen_r = choose(per_r.iter().filter_map(|(_, _, t)| t.choice())).unwrap_or(0);
        Self { per_r, chosen_r }
    }

    /// The chosen (R horizontal, R vertical, tuning).
    pub fn choice(&self) -> Option<&(f64, f64, Tuning)> {
        self.per_r.get(self.chosen_r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_outlier_prone_nominal_set_pushes_the_choice_off_the_paper_point() {
        // Nominal: steady Δq = 0.3 with one −0.5 outlier; attacked: Δq drops to −0.7.
        let mut nominal = Vec::new();
        for k in 0..5 {
            let mut q = vec![0.0];
            for t in 1..200 {
                let d = if t == 80 + k {
                    -0.5
                } else {
                    0.3 + 0.05 * ((t % 7) as f64 - 3.0) / 3.0
                };
                q.push(q[t - 1] + d);
            }
            nominal.push(q);
        }
        let mut attacked = Vec::new();
        for _ in 0..3 {
            let mut q = vec![0.0];
            for t in 1..200 {
                let d = if t >= 100 {
                    -0.7
                } else {
                    0.3 + 0.05 * ((t % 7) as f64 - 3.0) / 3.0
                };
                q.push(q[t - 1] + d);
            }
            attacked.push((q, Some(100)));
        }
        let tuning = grid_search(&DQ_GRID, 0.3, 0.04, &nominal, &attacked).unwrap();
        let c = tuning.choice().unwrap();
        assert_eq!(
            c.nominal_false_alarm_flights + c.attacked_false_alarms,
            0,
            "{tuning:?}"
        );
        assert_eq!(c.detected, 3);
        // The paper point (first) does alarm on the outliers.
        assert!(
            tuning.trials[0].nominal_false_alarm_flights > 0,
            "{tuning:?}"
        );
        assert_ne!(tuning.chosen, 0);
    }
}
