//! `driftguard calibrate --logs DIR`: fit a [`VehicleProfile`] to a vehicle's own
//! nominal flight logs.
//!
//! 1. The logs are split by name order into fit logs and held-out logs (every
//!    [`FitOptions::hold_out_every`]-th one held out).
//! 2. For every noise candidate of the grid ([`noise_grid`]: the companion filter's
//!    velocity random walk, the attitude error the shadows consider, the GNSS 1σ the
//!    statistic normalises by), every log is run through the core and the brain
//!    ([`super::reallogs::run_log_traced`]), nominal and with each attack written
//!    into it, and the `ins` statistic of each tick is kept. The statistic does
//!    not depend on the detector, so one run per log and candidate serves every
//!    detector point.
//! 3. Per candidate, μ0 and σ0 are the mean and standard deviation of the
//!    statistic over the fit logs' nominal ticks; each detector point of the grid
//!    (BOCPD's c, k and H, rising) is judged offline on the series
//!    ([`super::calibrate::first_alarm`]): false alarms on the fit and the held-out
//!    logs (nominal, and attacked before the onset), detections within the window
//!    on the fit logs.
//! 4. The choice (`best_point` in a candidate, [`fit`] across them): the fewest false
//!    alarms, then the most detections, then the shortest median delay; ties keep the
//!    first (the least noise).
//!
//! The chosen profile is then flown for real on every log (the batch the report
//! prints), and its calibration record says what it rests on: the hours, the false
//! alarms and their 95 % bound ([`false_alarm_bound_per_hour`]), the detections.

use std::path::Path;

use serde::Serialize;

use super::calibrate::SeriesKind;
use super::calibrate::{Point, first_alarm};
use super::reallogs::{BatchAttack, LogRun, RealLogError, run_log_traced};
use crate::agent::model::{InsParams, InsShadowDesign, ShadowCompare};
use crate::daemon::{BrainConfig, CoreConfig};
use crate::logs::ImportedLog;
use crate::monitor::profile::{
    DetectionCount, ImuProfile, NoiseProfile, PROFILE_FORMAT, ProfileCalibration, VehicleProfile,
    false_alarm_bound_per_hour,
};

/// A log to fit on.
#[derive(Debug, Clone)]
pub struct FitLog {
    /// Its file name.
    pub name: String,
    /// The log.
    pub log: ImportedLog,
}

impl FitLog {
    /// The primary IMU's rate, Hz (samples over the span; 0 without IMU).
    #[must_use]
    pub fn imu_rate_hz(&self) -> f64 {
        super::reallogs::imu_rate_hz(&self.log)
    }
}

/// One noise candidate: the profile's noise model and the shadows' considered
/// attitude error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NoiseCandidate {
    /// The noise model.
    pub noise: NoiseProfile,
    /// The shadow design.
    pub shadows: InsShadowDesign,
}

/// The noise grid, from the least noise to the most (the choice keeps the first
/// of equals): shadows living 4, 8 or 16 s, velocity random walk 0.2 or 0.4
/// m/s/√s, considered tilt 1 or 4°, GNSS horizontal 1σ 1.5 or 3 m (with velocity
/// 1σ 0.2 or 0.5 m/s), GNSS-against-baro vertical 1σ 8 or 16 m. The simulator's
/// figures are 32 s shadows, 0.02 m/s/√s, 0.1°, 1 m, 0.1 m/s and 2 m; a hobby
/// multirotor's vibration-aliased 25–50 Hz IMU snapshots, its AHRS, its
/// receiver's altitude and its baro in the propellers' wash are one to two orders
/// worse (on the 2014 erle copters the GNSS altitude and the baro part by 10–20 m
/// within a minute), and a short-lived shadow keeps its error small: a drag's
/// velocity step against 1–4 s of inertial prediction.
#[must_use]
pub fn noise_grid() -> Vec<NoiseCandidate> {
    let mut out = Vec::new();
    for &window_s in &[4.0, 8.0, 16.0] {
        for &gnss_v in &[8.0, 16.0] {
            for &(gnss_h, gnss_vel) in &[(1.5, 0.2), (3.0, 0.5)] {
                for &tilt in &[1.0, 4.0] {
                    for &vrw in &[0.2, 0.4] {
                        out.push(
                            candidate(vrw, tilt, gnss_h, gnss_vel, gnss_v).with_window(window_s),
                        );
                    }
                }
            }
        }
    }
    out
}

impl NoiseCandidate {
    /// This candidate with shadows living `window_s` (four of them, compared
    /// from a quarter of it for position, from 1 s or less for velocity).
    #[must_use]
    pub fn with_window(mut self, window_s: f64) -> Self {
        self.shadows.window_s = window_s;
        self.shadows.min_age_s = window_s / 4.0;
        self.shadows.velocity_min_age_s = Some((window_s / 8.0).min(1.0));
        self.shadows.velocity_window = if window_s < 8.0 { 2 } else { 5 };
        self
    }
}

/// A candidate of the grid (16 s shadows).
#[must_use]
pub fn candidate(
    vrw: f64,
    tilt_deg: f64,
    gnss_h_m: f64,
    gnss_vel_m_s: f64,
    gnss_v_m: f64,
) -> NoiseCandidate {
    // Yaw from a magnetometer on a hobby vehicle: a few degrees, worse than the
    // tilt the accelerometers hold.
    let yaw_deg = (2.5 * tilt_deg).max(5.0);
    NoiseCandidate {
        noise: NoiseProfile {
            velocity_random_walk_m_s_sqrt_s: vrw,
            attitude_roll_pitch_sigma_deg: tilt_deg,
            attitude_yaw_sigma_deg: yaw_deg,
            gnss_sigma_h_m: gnss_h_m,
            gnss_sigma_v_m: gnss_v_m,
            gnss_sigma_vel_m_s: gnss_vel_m_s,
        },
        shadows: InsShadowDesign {
            window_s: 16.0,
            count: 4,
            min_age_s: 4.0,
            compare: ShadowCompare::Largest,
            attitude_tilt_sigma_deg: tilt_deg,
            attitude_yaw_sigma_deg: yaw_deg,
            gnss_velocity: true,
            velocity_window: 5,
            velocity_min_age_s: Some(1.0),
        },
    }
}

/// The detector points judged per candidate: BOCPD's observation-variance scale c,
/// prior scale k and hazard H, alarming on a rise.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorGrid {
    /// c values.
    pub obs_var_scales: Vec<f64>,
    /// k values.
    pub prior_var_scales: Vec<f64>,
    /// H values.
    pub hazards: Vec<f64>,
    /// Warm-up, ticks.
    pub warmup: u64,
    /// τ on the MAP run length.
    pub tau: u64,
}

impl Default for DetectorGrid {
    fn default() -> Self {
        Self {
            obs_var_scales: vec![1.0, 2.0, 4.0, 8.0, 16.0],
            prior_var_scales: vec![16.0, 256.0],
            hazards: vec![1e-3],
            warmup: 20,
            tau: crate::monitor::PAPER_TAU,
        }
    }
}

/// How to fit.
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// The noise candidates, least noise first.
    pub grid: Vec<NoiseCandidate>,
    /// The detector points.
    pub detector: DetectorGrid,
    /// The attacks written into every log for the detection objective.
    pub attacks: Vec<BatchAttack>,
    /// Detection window after the onset, s.
    pub window_s: f64,
    /// Every n-th log (by name) is held out for the false-alarm rule (0: none).
    pub hold_out_every: usize,
    /// The command recorded in the profile.
    pub command: String,
    /// The profile's name.
    pub name: String,
}

/// One candidate's best detector point and its score.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CandidateScore {
    /// Index into the grid.
    pub candidate: usize,
    /// μ0 of the fit logs' nominal statistic.
    pub mu0: f64,
    /// σ0.
    pub sigma0: f64,
    /// The best point's c, k, H.
    pub obs_var_scale: f64,
    /// k.
    pub prior_var_scale: f64,
    /// H.
    pub hazard: f64,
    /// False alarms on the fit logs (nominal runs that alarm, attacked runs that
    /// alarm before the onset).
    pub false_alarms_fit: usize,
    /// On the held-out logs.
    pub false_alarms_held_out: usize,
    /// Attacked fit-log runs detected within the window.
    pub detected: usize,
    /// Attacked fit-log runs.
    pub attacked: usize,
    /// Median delay of the detected, s.
    pub median_delay_s: Option<f64>,
}

/// The fit's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct Fit {
    /// The chosen profile.
    pub profile: VehicleProfile,
    /// Every candidate's best point, in grid order.
    pub scores: Vec<CandidateScore>,
    /// The chosen candidate's index.
    pub chosen: usize,
    /// Runs that could not be made (log, reason).
    pub skipped: Vec<(String, String)>,
}

/// Why a fit failed.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// Too few usable logs.
    #[error("calibrate --logs: {0}")]
    Logs(String),
    /// A run failed.
    #[error(transparent)]
    Run(#[from] RealLogError),
    /// A detector refused its parameters.
    #[error(transparent)]
    Detect(#[from] crate::detect::DetectError),
}

/// The offset of the logarithm the profile's detector watches, ln(s + 0.5)
/// ([`crate::detect::LogScale`]): the flights' levels of s differ tenfold (0.06 on
/// one vehicle, 9 on another under the same noise model) and each flight's spread
/// grows with its level, so the detector judges the logarithm, whose spread is
/// nearly the same on every flight; the offset keeps a near-zero statistic's
/// wobble (0.06 to 0.2) from reading as a tripling.
pub const LOG_OFFSET: f64 = 0.5;

/// One run's statistic: (tick time µs, ln(s + [`LOG_OFFSET`])) for the ticks where
/// it was available, and the onset's time for an attacked run.
struct Series {
    held_out: bool,
    values: Vec<(u64, f64)>,
    onset_us: Option<u64>,
}

impl Series {
    fn from_run(run: &LogRun, held_out: bool) -> Self {
        Self {
            held_out,
            values: run
                .trace
                .iter()
                .filter_map(|p| {
                    p.statistic
                        .map(|s| (s + LOG_OFFSET).ln())
                        .filter(|y| y.is_finite())
                        .map(|y| (p.t_us, y))
                })
                .collect(),
            onset_us: run
                .onset_s
                .map(|o| run.first_fix_us + (o * 1e6).round().max(0.0) as u64),
        }
    }
}

/// The profile for `candidate` with detector `point`.
fn profile_of(
    c: &NoiseCandidate,
    p: &Point,
    tau: u64,
    imu: ImuProfile,
    name: &str,
) -> VehicleProfile {
    VehicleProfile {
        format: PROFILE_FORMAT,
        name: name.to_owned(),
        imu,
        noise: c.noise,
        ins: InsParams {
            mu0: p.mu0,
            sigma0: p.sigma0,
            obs_var_scale: p.obs_var_scale,
            prior_var_scale: p.prior_var_scale,
            hazard: p.hazard,
            tau,
            warmup: p.warmup,
            gnss_r_horizontal_m: c.noise.gnss_sigma_h_m,
            gnss_r_vertical_m: c.noise.gnss_sigma_v_m,
            shadows: c.shadows,
            false_alarm_flights: None,
            hover_flights: None,
            rising: true,
            log_offset: Some(LOG_OFFSET),
        },
        calibration: None,
    }
}

/// The IMU part of a profile fitted on logs whose slowest IMU runs at `min_hz`:
/// the check stands down below 60 % of it over a second (30 % loss each way on
/// a link keeps ≈ 70 % of the samples).
#[must_use]
pub fn imu_profile(min_hz: f64) -> ImuProfile {
    ImuProfile {
        calibrated_min_rate_hz: min_hz,
        min_rate_hz: ((0.6 * min_hz).floor() as u32).max(4),
    }
}

/// Fit a profile on `logs` (see the module docs).
///
/// # Errors
/// [`FitError`] for fewer than two usable logs or a failing run.
pub fn fit(
    logs: &[FitLog],
    brain: &BrainConfig,
    core: &CoreConfig,
    opts: &FitOptions,
) -> Result<Fit, FitError> {
    let usable: Vec<&FitLog> = logs.iter().filter(|l| l.imu_rate_hz() > 0.0).collect();
    if usable.len() < 2 {
        return Err(FitError::Logs(format!(
            "{} logs with an IMU; the fit needs at least 2 (one to fit, one held out)",
            usable.len()
        )));
    }
    let min_hz = usable
        .iter()
        .map(|l| l.imu_rate_hz())
        .fold(f64::INFINITY, f64::min);
    let imu = imu_profile(min_hz.round());
    let held =
        |i: usize| opts.hold_out_every > 0 && i % opts.hold_out_every == opts.hold_out_every - 1;
    let mut scores = Vec::new();
    let mut skipped = Vec::new();
    let mut best: Option<(usize, Point, (usize, usize, f64))> = None;
    let per_candidate = run_candidates(&usable, brain, core, opts, imu, &held);
    for (ci, (_, (series, skips))) in opts.grid.iter().zip(per_candidate).enumerate() {
        if ci == 0 {
            skipped = skips;
        }
        let fit_values: Vec<f64> = series
            .iter()
            .filter(|s| !s.held_out && s.onset_us.is_none())
            .flat_map(|s| s.values.iter().map(|v| v.1))
            .collect();
        let (mu0, pooled) = mean_std(&fit_values);
        let within = within_flight_sigma(&series);
        if !(pooled.is_finite() && pooled > 0.0) {
            continue;
        }
        let sigmas: Vec<f64> = [within, pooled]
            .into_iter()
            .filter(|s| s.is_finite() && *s > 0.0)
            .collect();
        let score = best_point(ci, mu0, &sigmas, &series, opts)?;
        let key = (
            score.0.false_alarms_fit + score.0.false_alarms_held_out,
            usize::MAX - score.0.detected,
            score.0.median_delay_s.unwrap_or(f64::INFINITY),
        );
        let better = match &best {
            None => true,
            Some((_, _, k0)) => {
                (key.0, key.1) < (k0.0, k0.1) || ((key.0, key.1) == (k0.0, k0.1) && key.2 < k0.2)
            }
        };
        if better {
            best = Some((ci, score.1, key));
        }
        scores.push(score.0);
    }
    let (chosen, point, _) =
        best.ok_or_else(|| FitError::Logs("no candidate gave a statistic".to_owned()))?;
    let mut profile = profile_of(
        &opts.grid[chosen],
        &point,
        opts.detector.tau,
        imu,
        &opts.name,
    );
    profile.calibration = Some(record(&profile, &usable, brain, core, opts, &held)?);
    Ok(Fit {
        profile,
        chosen,
        scores,
        skipped,
    })
}

/// One candidate's series and the runs that could not be made (log, reason).
type CandidateRuns = (Vec<Series>, Vec<(String, String)>);

/// Every candidate's series (and the runs that could not be made), the candidates
/// shared over the machine's cores (the result does not depend on the threads:
/// each candidate's runs are its own).
fn run_candidates(
    logs: &[&FitLog],
    brain: &BrainConfig,
    core: &CoreConfig,
    opts: &FitOptions,
    imu: ImuProfile,
    held: &(dyn Fn(usize) -> bool + Sync),
) -> Vec<CandidateRuns> {
    let threads = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let one = |cand: &NoiseCandidate| {
        let probe = profile_of(
            cand,
            &Point {
                mu0: 1.0,
                sigma0: 1.0,
                obs_var_scale: 8.0,
                prior_var_scale: 16.0,
                hazard: 1e-3,
                warmup: opts.detector.warmup,
                rising: true,
            },
            opts.detector.tau,
            imu,
            &opts.name,
        );
        let cfg = BrainConfig {
            profile: Some(probe),
            ..brain.clone()
        };
        let (mut series, mut skipped) = (Vec::new(), Vec::new());
        for (i, l) in logs.iter().enumerate() {
            let attacks = opts.attacks.iter().map(|(n, a)| Some((n.as_str(), a)));
            for case in std::iter::once(None).chain(attacks) {
                match run_log_traced(&l.name, &l.log, &cfg, core, case) {
                    Ok(r) => series.push(Series::from_run(&r, held(i))),
                    Err(e) => skipped.push((
                        format!("{} ({})", l.name, case.map_or("none", |c| c.0)),
                        e.to_string(),
                    )),
                }
            }
        }
        (series, skipped)
    };
    let mut out: Vec<Option<CandidateRuns>> = (0..opts.grid.len()).map(|_| None).collect();
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let one = &one;
                scope.spawn(move || {
                    opts.grid
                        .iter()
                        .enumerate()
                        .filter(|(i, _)| i % threads == t)
                        .map(|(i, c)| (i, one(c)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for h in handles {
            let done = match h.join() {
                Ok(done) => done,
                Err(panic) => std::panic::resume_unwind(panic),
            };
            for (i, r) in done {
                out[i] = Some(r);
            }
        }
    });
    out.into_iter().flatten().collect()
}

/// The chosen profile flown on every log for its calibration record.
fn record(
    profile: &VehicleProfile,
    logs: &[&FitLog],
    brain: &BrainConfig,
    core: &CoreConfig,
    opts: &FitOptions,
    held: &(dyn Fn(usize) -> bool + Sync),
) -> Result<ProfileCalibration, FitError> {
    let cfg = BrainConfig {
        profile: Some(profile.clone()),
        ..brain.clone()
    };
    let (mut hours, mut false_alarms) = (0.0, 0u64);
    let mut detection: Vec<DetectionCount> = opts
        .attacks
        .iter()
        .map(|(label, _)| DetectionCount {
            attack: label.clone(),
            detected: 0,
            runs: 0,
        })
        .collect();
    for (i, l) in logs.iter().enumerate() {
        let nominal = super::reallogs::run_log(&l.name, &l.log, &cfg, core, None)?;
        hours += nominal.fix_span_s / 3600.0;
        false_alarms += u64::from(nominal.alarm_s.is_some());
        if held(i) {
            continue;
        }
        for ((_, attack), count) in opts.attacks.iter().zip(&mut detection) {
            let label = &count.attack;
            if let Ok(r) =
                super::reallogs::run_log(&l.name, &l.log, &cfg, core, Some((label, attack)))
            {
                count.runs += 1;
                count.detected += usize::from(r.detected_within(opts.window_s));
            }
        }
    }
    let split = |want: bool| {
        logs.iter()
            .enumerate()
            .filter(|(i, _)| held(*i) == want)
            .map(|(_, l)| l.name.clone())
            .collect()
    };
    Ok(ProfileCalibration {
        command: opts.command.clone(),
        fit_logs: split(false),
        held_out_logs: split(true),
        flight_hours: hours,
        false_alarms,
        false_alarm_bound_per_hour: false_alarm_bound_per_hour(false_alarms, hours),
        detection,
        window_s: opts.window_s,
    })
}

/// The pooled within-flight standard deviation of the fit logs' nominal statistic,
/// √(Σ (n_i − 1) var_i / Σ (n_i − 1)). BOCPD learns each flight's own level (its
/// prior on a segment's mean, k·σ0², spans the flights' levels) and judges the
/// spread about it by c·σ0²: on real vehicles the flights' levels differ far more
/// than a flight varies about its own (the statistic's median is 0.06 on one
/// vehicle and 9 on another under the same noise model), so σ0 from all the ticks
/// together would hide every change.
fn within_flight_sigma(series: &[Series]) -> f64 {
    let (mut ss, mut dof) = (0.0, 0.0);
    for s in series
        .iter()
        .filter(|s| !s.held_out && s.onset_us.is_none())
    {
        let xs: Vec<f64> = s.values.iter().map(|v| v.1).collect();
        if xs.len() < 2 {
            continue;
        }
        let (_, sd) = mean_std(&xs);
        ss += sd * sd * (xs.len() - 1) as f64;
        dof += (xs.len() - 1) as f64;
    }
    if dof > 0.0 {
        (ss / dof).sqrt()
    } else {
        f64::NAN
    }
}

/// The best detector point of one candidate on its series, over σ0 in `sigmas`
/// and the detector grid.
fn best_point(
    ci: usize,
    mu0: f64,
    sigmas: &[f64],
    series: &[Series],
    opts: &FitOptions,
) -> Result<(CandidateScore, Point), FitError> {
    let g = &opts.detector;
    let mut best: Option<(CandidateScore, Point)> = None;
    for &sigma0 in sigmas {
        for &hazard in &g.hazards {
            for &obs_var_scale in &g.obs_var_scales {
                for &prior_var_scale in &g.prior_var_scales {
                    let p = Point {
                        mu0,
                        sigma0,
                        obs_var_scale,
                        prior_var_scale,
                        hazard,
                        warmup: g.warmup,
                        rising: true,
                    };
                    let s = score(ci, &p, series, opts.window_s)?;
                    let key = |s: &CandidateScore| {
                        (
                            s.false_alarms_fit + s.false_alarms_held_out,
                            usize::MAX - s.detected,
                            s.median_delay_s.unwrap_or(f64::INFINITY),
                        )
                    };
                    let better = match &best {
                        None => true,
                        Some((b, _)) => {
                            let (k, k0) = (key(&s), key(b));
                            (k.0, k.1) < (k0.0, k0.1) || ((k.0, k.1) == (k0.0, k0.1) && k.2 < k0.2)
                        }
                    };
                    if better {
                        best = Some((s, p));
                    }
                }
            }
        }
    }
    best.ok_or_else(|| FitError::Logs("an empty detector grid".to_owned()))
}

/// Score one detector point over the series.
fn score(
    ci: usize,
    p: &Point,
    series: &[Series],
    window_s: f64,
) -> Result<CandidateScore, FitError> {
    let (mut fa_fit, mut fa_held, mut detected, mut attacked) = (0, 0, 0, 0);
    let mut delays = Vec::new();
    for s in series {
        let xs: Vec<f64> = s.values.iter().map(|v| v.1).collect();
        let alarm_us = first_alarm(&xs, SeriesKind::Levels, p)?.map(|i| s.values[i].0);
        let early = match (alarm_us, s.onset_us) {
            (Some(_), None) => true,
            (Some(a), Some(o)) => a < o,
            _ => false,
        };
        if early {
            if s.held_out {
                fa_held += 1;
            } else {
                fa_fit += 1;
            }
        }
        if let (Some(o), false) = (s.onset_us, s.held_out) {
            attacked += 1;
            if let Some(a) = alarm_us.filter(|&a| a >= o) {
                let d = (a - o) as f64 * 1e-6;
                if d <= window_s {
                    detected += 1;
                    delays.push(d);
                }
            }
        }
    }
    delays.sort_by(f64::total_cmp);
    Ok(CandidateScore {
        candidate: ci,
        mu0: p.mu0,
        sigma0: p.sigma0,
        obs_var_scale: p.obs_var_scale,
        prior_var_scale: p.prior_var_scale,
        hazard: p.hazard,
        false_alarms_fit: fa_fit,
        false_alarms_held_out: fa_held,
        detected,
        attacked,
        median_delay_s: delays.get(delays.len() / 2).copied(),
    })
}

fn mean_std(xs: &[f64]) -> (f64, f64) {
    if xs.len() < 2 {
        return (f64::NAN, f64::NAN);
    }
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, v.sqrt())
}

/// The logs of `dir` (by name), opened; those that cannot be read are returned
/// apart with the reason.
#[must_use]
pub fn open_logs(paths: &[std::path::PathBuf]) -> (Vec<FitLog>, Vec<(String, String)>) {
    let mut ok = Vec::new();
    let mut bad = Vec::new();
    for p in paths {
        let name = file_name(p);
        match crate::logs::open(p) {
            Ok(log) => ok.push(FitLog { name, log }),
            Err(e) => bad.push((name, e.to_string())),
        }
    }
    (ok, bad)
}

fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// The fit in words: every candidate's best point, the chosen one marked, then what
/// the profile rests on.
#[must_use]
pub fn report(fit: &Fit, opts: &FitOptions) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "candidate   vrw   tilt° gnss_h  vel_σ     mu0  sigma0    c    k       H  FA fit  FA held  detected  median"
    );
    for s in &fit.scores {
        let c = &opts.grid[s.candidate];
        let _ = writeln!(
            out,
            "{:>9} {:>5} {:>6} {:>6} {:>6} {:>7.3} {:>7.3} {:>4} {:>4} {:>7} {:>7} {:>8} {:>5}/{:<4} {:>6}{}",
            s.candidate,
            c.noise.velocity_random_walk_m_s_sqrt_s,
            c.noise.attitude_roll_pitch_sigma_deg,
            c.noise.gnss_sigma_h_m,
            c.noise.gnss_sigma_vel_m_s,
            s.mu0,
            s.sigma0,
            s.obs_var_scale,
            s.prior_var_scale,
            s.hazard,
            s.false_alarms_fit,
            s.false_alarms_held_out,
            s.detected,
            s.attacked,
            s.median_delay_s
                .map_or_else(|| "-".to_owned(), |d| format!("{d:.1} s")),
            if s.candidate == fit.chosen {
                "  chosen"
            } else {
                ""
            }
        );
    }
    for (what, why) in &fit.skipped {
        let _ = writeln!(out, "not run: {what}: {why}");
    }
    if let Some(c) = &fit.profile.calibration {
        let _ = writeln!(
            out,
            "profile {}: {} fit logs, {} held out, {:.2} flight hours, {} false alarms (95 % bound {:.2} per flight hour), IMU from {} Hz (stands down below {} samples/s)",
            fit.profile.name,
            c.fit_logs.len(),
            c.held_out_logs.len(),
            c.flight_hours,
            c.false_alarms,
            c.false_alarm_bound_per_hour,
            fit.profile.imu.calibrated_min_rate_hz,
            fit.profile.imu.min_rate_hz
        );
        for d in &c.detection {
            let _ = writeln!(
                out,
                "  {}: {} of {} fit logs alarmed within {} s",
                d.attack, d.detected, d.runs, c.window_s
            );
        }
    }
    out
}
