//! The calibration pipeline of a run: everything `driftguard eval` decides
//! before the first test episode, from the model and the CALIBRATION seeds
//! only (the test seeds are never seen here).
//!
//! In order (the command line calls each step and does the file I/O in
//! between):
//! 1. [`model_inputs`]: the model's μ0, σ0 of q and the first test seed
//!    (which must lie in the model's test range);
//! 2. [`fly_calibration`]: nominal flights (seeds `calibration_base + j`)
//!    for q, Δq and the kinematic innovation, and attacked flights of the
//!    main attack on the same seeds;
//! 3. [`train_lstm_ae`]: the LSTM autoencoder on the q of the first
//!    [`LSTM_AE_FLIGHTS`] nominal calibration flights (unless one is loaded);
//! 4. [`detector_specs`]: the compared detectors in the table's order, with
//!    the statistics measured in 2 and the `bocpd_dq` tuning
//!    ([`super::calibrate`]); `ins` from the model's `detectors` table (tuned by
//!    `driftguard calibrate`, [`calibrate_model`], over the aided filter's R too:
//!    [`ins_params`]);
//! 5. [`eval_config`]: the run's [`EvalConfig`].

use driftguard_sitl::gnss::AttackKind;
use driftguard_sitl::scenario::Scenario;

use super::calibrate::{self, Tuning};
use super::episode::run_episode;
use super::{EvalConfig, EvalError};
use crate::agent::{BocpdParams, Calibration, DetectorCalibration, InsParams, Model};
use crate::detect::lstm_ae::{LstmAe, LstmAeConfig, LstmAeError};
use crate::detect::page_hinkley::PageHinkleyConfig;
use crate::detect::{DetectError, ThresholdConfig};
use crate::monitor::Policy;
use crate::monitor::detectors::{self, DetectorSpec};
use crate::monitor::ins::InsConfig;

/// The nominal calibration flights (the first ones) whose q trains the LSTM
/// autoencoder.
pub const LSTM_AE_FLIGHTS: usize = 50;

/// The options of a run that decide its configuration (the command line's
/// flags, parsed and checked).
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    /// Attacked test episodes of the main attack.
    pub episodes: usize,
    /// The main attack.
    pub attack: String,
    /// Nominal flights for the false-alarm rate (default: 800, ≥ 10 h).
    pub nominal_flights: Option<usize>,
    /// Episodes per attack type and per drift-rate level.
    pub sweep_episodes: usize,
    /// Drift-rate levels, const-velocity speeds in m/s.
    pub rates_m_s: Vec<f64>,
    /// Drift-duration levels of the paper's drift attack, T_drift in ticks.
    pub durations_steps: Vec<u32>,
    /// Detector that drives the fallback.
    pub primary: String,
    /// Nominal calibration flights.
    pub calibration_flights: usize,
    /// Attacked calibration flights (main attack).
    pub calibration_attacked: usize,
}

/// The model's calibration (μ0, σ0 of q) and the first test seed: `seed`,
/// or the model's test range base when absent.
///
/// # Errors
/// [`EvalError::NoCalibration`] if the model was never calibrated,
/// [`EvalError::SeedNotInTestRange`] for a seed below the test range.
pub fn model_inputs(model: &Model, seed: Option<u64>) -> Result<(Calibration, u64), EvalError> {
    let cal = model.meta.calibration.ok_or(EvalError::NoCalibration)?;
    let seeds = model.meta.seeds;
    let seed = seed.unwrap_or(seeds.test_base);
    if seed < seeds.test_base {
        return Err(EvalError::SeedNotInTestRange {
            seed,
            test_base: seeds.test_base,
        });
    }
    Ok((cal, seed))
}

/// What the calibration flights measured.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationData {
    /// q of the first [`LSTM_AE_FLIGHTS`] nominal flights, as f32 (the LSTM
    /// autoencoder's training series).
    pub lstm_q: Vec<Vec<f32>>,
    /// q per nominal flight.
    pub nominal_q: Vec<Vec<f64>>,
    /// q and the onset tick per attacked flight.
    pub attacked_q: Vec<(Vec<f64>, Option<usize>)>,
    /// The finite kinematic innovations of every nominal flight, metres.
    pub innovation_m: Vec<f64>,
    /// The `ins` statistic per tick of each nominal flight (NaN while unavailable).
    pub nominal_ins: Vec<Vec<f64>>,
    /// The `ins` statistic of each attacked flight (main attack), with its onset tick.
    pub attacked_ins: Vec<(Vec<f64>, Option<usize>)>,
    /// The finite Δq_t = q_t − q_{t−1} of every nominal flight.
    pub dq: Vec<f64>,
}

/// Fly `nominal` nominal and `attacked` attacked (under `attack`)
/// calibration flights, world seeds `calibration_base + j`, with the paper's
/// BOCPD, Page-Hinkley and the threshold detector (alarms only), the `ins` check
/// set to `ins`.
///
/// # Errors
/// An unknown attack name, a detector that cannot be built, a failing
/// flight.
pub fn fly_calibration(
    scenario: &Scenario,
    model: &Model,
    cal: Calibration,
    attack: &str,
    nominal: usize,
    attacked: usize,
    ins: InsConfig,
) -> Result<CalibrationData, EvalError> {
    // The primary (first) is the any-of with no members, which never alarms: no
    // latch stops the `ins` check's aided filter taking fixes (q, Δq and the
    // innovation do not depend on the latch with no response).
    let base_specs = vec![
        DetectorSpec::AnyOf,
        DetectorSpec::paper_bocpd(cal),
        DetectorSpec::PageHinkley(PageHinkleyConfig::default()),
        DetectorSpec::Threshold(ThresholdConfig::default()),
    ];
    let main_attack: AttackKind = attack.parse().map_err(|e| EvalError::Invalid {
        flag: "--attack",
        reason: format!("{e}"),
    })?;
    let calibration_base = model.meta.seeds.calibration_base;
    let mut data = CalibrationData {
        lstm_q: Vec::new(),
        nominal_q: Vec::new(),
        attacked_q: Vec::new(),
        innovation_m: Vec::new(),
        dq: Vec::new(),
        nominal_ins: Vec::new(),
        attacked_ins: Vec::new(),
    };
    let fly = |attack, seed| fly_one(scenario, model, &base_specs, attack, seed, ins);
    for j in 0..nominal {
        let tr = fly(None, calibration_base + j as u64)?;
        if j < LSTM_AE_FLIGHTS {
            data.lstm_q.push(tr.q.iter().map(|&q| q as f32).collect());
        }
        data.innovation_m
            .extend(tr.innovation_m.iter().copied().filter(|x| x.is_finite()));
        data.dq.extend(
            tr.q.windows(2)
                .map(|w| w[1] - w[0])
                .filter(|x| x.is_finite()),
        );
        data.nominal_q.push(tr.q);
        data.nominal_ins.push(tr.ins_statistic);
    }
    for j in 0..attacked {
        let tr = fly(Some(main_attack), calibration_base + j as u64)?;
        data.attacked_ins.push((tr.ins_statistic, tr.onset_step));
        data.attacked_q.push((tr.q, tr.onset_step));
    }
    Ok(data)
}

fn fly_one(
    scenario: &Scenario,
    model: &Model,
    specs: &[DetectorSpec],
    attack: Option<AttackKind>,
    seed: u64,
    ins: InsConfig,
) -> Result<super::episode::EpisodeTrace, EvalError> {
    run_episode(
        scenario,
        model,
        model.policy(),
        detectors::build_all(specs).map_err(EvalError::CalibrationDetector)?,
        0,
        Policy::alarm_only(),
        attack,
        seed,
        ins,
    )
    .map_err(EvalError::CalibrationFlight)
}

/// The nominal calibration flights `ins`'s zero-false-alarm rule is checked on
/// (at least; ≈ 10 flight hours, like the test's nominal set): zero false alarms
/// in 200 flights bounded the per-flight rate only to ≈ 1.5 % (95 %), and a
/// design with none there raised 8 in the 800 nominal test flights
/// (`docs/measurements.md`, "Longer-lived shadows"); 800 bound it to ≈ 0.4 %. With the
/// one-sided alarm the grid's most sensitive point without a false alarm
/// in 800 calibration flights raised 3 in the fresh block's 800 test flights (0 in the
/// default block's): a rate of ≈ 0.2 % per flight, which 800 flights cannot tell from
/// zero. 3200 (≈ 40 h) bound it to ≈ 0.09 %, i.e. ≤ 0.75 expected in a 10 h block,
/// and a table so chosen with the averaged GNSS velocity did raise
/// one in the 800 nominal test flights. 12 800 (≈ 160 h) bound it to ≈ 0.023 %
/// (3/12 800, 95 %): ≤ 0.19 expected in a 10 h block, a chance of ≤ 17 % of any.
pub const INS_FALSE_ALARM_FLIGHTS: usize = 12_800;

/// One nominal hover per this many false-alarm missions (400 hovers of 100 s,
/// ≈ 11 h, at the default) joins `ins`'s zero-false-alarm rule. Without them
/// the rule saw missions of ≤ 56 s only, whose shadows never reach a second
/// generation's later ages: the table so chosen (H 1e-2) raised 13 and 19 false
/// alarms in two 10 h blocks of test hovers, all after 65 s (`docs/measurements.md`,
/// "Hovering"); on 360 calibration-range hovers H 1e-2 raised 19, H 1e-3 none.
pub const INS_MISSIONS_PER_HOVER: usize = 8;

/// The hovers' seeds: the calibration base + this + j (apart from the missions'
/// base + j and from the 900 200 000 block `ins_long_hover` explored).
pub const INS_HOVER_SEED_OFFSET: u64 = 300_000;

/// The speeds of the slow drags `ins` is also calibrated on, m/s: the issue's
/// 1 m/s and its slowest, 0.5 m/s. Why the second: every point of the grid
/// without a false alarm caught all the 1 m/s drags and the paper's drift, so
/// the rule's "most detections" chose nothing and the median delay picked the
/// point; the 0.5 m/s drag, a few σ of the velocity part for the few seconds a
/// shadow started before it stays young, is where the points differ (98 to 140
/// of the 150 attacked flights among the points without a false alarm, in the
/// calibration `docs/measurements.md` records).
pub const INS_SLOW_DRAGS_M_S: [f64; 2] = [1.0, 0.5];

/// Whether `ins` is also calibrated on the altitude drift (the scenario's
/// `attack.altitude_rate`): the bars name it, and without it the rule
/// never saw the vertical part it is caught by: with the filter's attitude-error
/// states the tighter shadows, calibrated without it, move the chosen point to a
/// prior scale that catches the altitude drift in 86 % of the test flights
/// against 98 % with it (`docs/measurements.md`, look 14).
pub const INS_CALIBRATES_ON_ALTITUDE: bool = true;

/// The `ins` statistic of calibration flights flown with the check set to `ins`:
/// `nominal` nominal flights, and `attacked` flights of each of `attack`, a
/// const-velocity drag at each of [`INS_SLOW_DRAGS_M_S`] along the scenario's
/// direction and (with [`INS_CALIBRATES_ON_ALTITUDE`]) the altitude drift
/// (the same calibration seeds; the test seeds are never flown here), and
/// `hovers` nominal hovers ([`super::episode::hover_ins_statistic`], seeds from
/// [`INS_HOVER_SEED_OFFSET`]) after the nominal missions. Returns (nominal series,
/// attacked (series, onset)).
///
/// # Errors
/// As [`fly_calibration`].
pub fn fly_ins_calibration(
    scenario: &Scenario,
    model: &Model,
    attack: &str,
    nominal: usize,
    attacked: usize,
    hovers: usize,
    ins: InsConfig,
) -> Result<InsSeries, EvalError> {
    let main_attack: AttackKind = attack.parse().map_err(|e| EvalError::Invalid {
        flag: "--attack",
        reason: format!("{e}"),
    })?;
    // The statistic depends on no detector but on the latch (the aided filter takes
    // fixes until it): the one primary is the any-of with no members, which never
    // alarms, so the statistic is the unlatched one throughout.
    let specs = [DetectorSpec::AnyOf];
    let base = model.meta.seeds.calibration_base;
    let slow = INS_SLOW_DRAGS_M_S.map(|speed| {
        let mut s = scenario.clone();
        let v = s.attack.velocity_enu_m_s;
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if n > 0.0 {
            s.attack.velocity_enu_m_s = v.map(|x| x / n * speed);
        }
        s
    });
    let mut out = InsSeries::default();
    for j in 0..nominal {
        let tr = fly_one(scenario, model, &specs, None, base + j as u64, ins)?;
        out.nominal.push(tr.ins_statistic);
    }
    // The hovers after the missions (μ0, σ0 are taken on the first missions only).
    let ticks = scenario.max_steps as usize;
    for j in 0..hovers {
        let seed = base + INS_HOVER_SEED_OFFSET + j as u64;
        out.nominal.push(
            super::episode::hover_ins_statistic(scenario, model, seed, ticks, ins)
                .map_err(EvalError::CalibrationFlight)?,
        );
    }
    let drags = slow.iter().map(|s| (s, AttackKind::ConstVelocity));
    let altitude = INS_CALIBRATES_ON_ALTITUDE
        .then_some((scenario, AttackKind::Altitude))
        .filter(|_| main_attack != AttackKind::Altitude);
    for (s, a) in std::iter::once((scenario, main_attack))
        .chain(drags)
        .chain(altitude)
    {
        for j in 0..attacked {
            let tr = fly_one(s, model, &specs, Some(a), base + j as u64, ins)?;
            out.attacked.push((tr.ins_statistic, tr.onset_step));
        }
    }
    Ok(out)
}

/// The `ins` statistic of a set of calibration flights.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct InsSeries {
    /// Per nominal flight.
    pub nominal: Vec<Vec<f64>>,
    /// Per attacked flight, with its onset tick.
    pub attacked: Vec<(Vec<f64>, Option<usize>)>,
}

/// The check's settings with the aided filter's GNSS 1σ `r_h_m` horizontal,
/// `r_v_m` vertical, as the monitor runs it ([`detectors::ins_with_r`]).
#[must_use]
pub fn ins_with_r(r_h_m: f64, r_v_m: f64) -> InsConfig {
    detectors::ins_with_r(r_h_m, r_v_m)
}

/// μ0, σ0 of the finite values of nominal `ins` series.
#[must_use]
pub fn ins_stats(nominal: &[Vec<f64>]) -> (f64, f64) {
    let all: Vec<f64> = nominal
        .iter()
        .flatten()
        .copied()
        .filter(|x| x.is_finite())
        .collect();
    calibration_stats(&all)
}

/// `ins`'s parameters: for every R of [`calibrate::INS_R_HORIZONTAL_M`] (vertical
/// [`calibrate::INS_R_VERTICAL_RATIO`] × it), the calibration flights of
/// [`fly_ins_calibration`] flown with that R and the default shadow design
/// (max(`nominal`, `false_alarm`) nominal flights, [`INS_FALSE_ALARM_FLIGHTS`] for a table
/// to fly with; one thread per R,
/// the result does not depend on the threads), μ0, σ0 of the statistic of the
/// first `nominal` nominal flights and [`calibrate::INS_GRID`] searched on all of
/// them; the R whose choice wins ([`calibrate::InsTuning`]).
///
/// # Errors
/// As [`fly_ins_calibration`]; [`EvalError::CalibrationDetector`] from the tuning.
pub fn ins_params(
    scenario: &Scenario,
    model: &Model,
    attack: &str,
    nominal: usize,
    attacked: usize,
    false_alarm: usize,
) -> Result<(InsParams, calibrate::InsTuning), EvalError> {
    let false_alarm_nominal = nominal.max(false_alarm);
    let hovers = false_alarm_nominal / INS_MISSIONS_PER_HOVER;
    let rs: Vec<(f64, f64)> = calibrate::INS_R_HORIZONTAL_M
        .iter()
        .map(|&h| (h, h * calibrate::INS_R_VERTICAL_RATIO))
        .collect();
    let results: Vec<Result<(f64, f64, Tuning), EvalError>> = std::thread::scope(|sc| {
        let handles: Vec<_> = rs
            .iter()
            .map(|&(h, v)| {
                sc.spawn(move || {
                    let series = fly_ins_calibration(
                        scenario,
                        model,
                        attack,
                        false_alarm_nominal,
                        attacked,
                        hovers,
                        ins_with_r(h, v),
                    )?;
                    // μ0, σ0 on the first `nominal` flights (the ones the q-based
                    // calibration flies too), the zero-false-alarm rule on all.
                    let (mu0, sigma0) = ins_stats(&series.nominal[..nominal]);
                    let t = calibrate::grid_search(
                        &calibrate::INS_GRID,
                        mu0,
                        sigma0,
                        &series.nominal,
                        &series.attacked,
                    )
                    .map_err(EvalError::CalibrationDetector)?;
                    Ok((h, v, t))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(EvalError::Invalid {
                        flag: "calibrate",
                        reason: "an ins calibration thread panicked".to_owned(),
                    })
                })
            })
            .collect()
    });
    let per_r = results.into_iter().collect::<Result<Vec<_>, _>>()?;
    let tuning = calibrate::InsTuning::new(per_r);
    let (h, v, t) = tuning.choice().cloned().ok_or_else(|| EvalError::Invalid {
        flag: "calibrate",
        reason: "empty ins grid".to_owned(),
    })?;
    let trial = t.choice().cloned().ok_or_else(|| EvalError::Invalid {
        flag: "calibrate",
        reason: "empty ins grid".to_owned(),
    })?;
    let cfg = calibrate::ins_bocpd_config(trial.hazard);
    let params = InsParams {
        mu0: t.mu0,
        sigma0: t.sigma0,
        obs_var_scale: trial.obs_var_scale,
        prior_var_scale: trial.prior_var_scale,
        hazard: cfg.hazard,
        tau: cfg.tau,
        warmup: cfg.warmup,
        gnss_r_horizontal_m: h,
        gnss_r_vertical_m: v,
        shadows: crate::monitor::ins::InsShadowDesign::DEFAULT,
        false_alarm_flights: Some(false_alarm_nominal),
        hover_flights: Some(hovers),
        rising: calibrate::INS_GRID.rising,
        log_offset: None,
    };
    Ok((params, tuning))
}

/// Train the LSTM autoencoder (default settings) on [`CalibrationData::lstm_q`];
/// the file's provenance names the seeds (from `calibration_base`).
///
/// # Errors
/// [`LstmAeError`] if the flights give too little data.
pub fn train_lstm_ae(data: &CalibrationData, calibration_base: u64) -> Result<LstmAe, LstmAeError> {
    let provenance = format!(
        "driftguard eval: trained on nominal q of calibration seeds {}..{} (end exclusive)",
        calibration_base,
        calibration_base + data.lstm_q.len() as u64
    );
    LstmAe::train(&data.lstm_q, LstmAeConfig::default(), &provenance)
}

/// Mean and population standard deviation with σ floored at 1e-9 (no
/// values: mean −0.0, the empty sum divided by 1).
fn calibration_stats(xs: &[f64]) -> (f64, f64) {
    let (m, s) = crate::stats::mean_std(xs);
    (m, s.max(1e-9))
}

/// `bocpd_dq`'s parameters from the calibration flights: μ0, σ0 of the nominal Δq,
/// hazard and variance inflation tuned on the calibration seeds
/// ([`calibrate::grid_search`] on [`calibrate::DQ_GRID`]; the paper's hazard and no inflation if no setting
/// qualifies), the paper's τ and warm-up; and the tuning itself.
///
/// # Errors
/// [`DetectError`] for statistics the tuning's detectors refuse.
pub fn bocpd_dq_params(data: &CalibrationData) -> Result<(BocpdParams, Tuning), DetectError> {
    let (dqmu, dqsd) = calibration_stats(&data.dq);
    let tuning = calibrate::grid_search(
        &calibrate::DQ_GRID,
        dqmu,
        dqsd,
        &data.nominal_q,
        &data.attacked_q,
    )?;
    let (hazard, obs_var_scale) = tuning
        .choice()
        .map_or((crate::monitor::PAPER_HAZARD, 1.0), |t| {
            (t.hazard, t.obs_var_scale)
        });
    let cfg = calibrate::bocpd_config(hazard);
    let params = BocpdParams {
        mu0: dqmu,
        sigma0: dqsd,
        obs_var_scale,
        hazard: cfg.hazard,
        tau: cfg.tau,
        warmup: cfg.warmup,
    };
    Ok((params, tuning))
}

/// The model's `detectors` table from calibration flights of `attack` (the flights
/// of [`fly_calibration`] with `model`'s calibration seeds) and `ins`'s parameters,
/// recording `command`.
///
/// # Errors
/// As [`bocpd_dq_params`].
pub fn detector_calibration(
    data: &CalibrationData,
    ins: Option<InsParams>,
    model: &Model,
    attack: &str,
    command: String,
) -> Result<DetectorCalibration, DetectError> {
    let (bocpd_dq, _) = bocpd_dq_params(data)?;
    Ok(DetectorCalibration {
        command,
        seed_base: model.meta.seeds.calibration_base,
        nominal_flights: data.nominal_q.len(),
        attacked_flights: data.attacked_q.len(),
        attack: attack.to_owned(),
        bocpd_dq,
        ins,
    })
}

/// `driftguard calibrate`: fly `nominal` + `attacked` calibration flights of `model`
/// (and, per R of `ins`'s grid, max(`nominal`, `ins_false_alarm`) nominal + 3 ×
/// `attacked`: [`ins_params`]) and return its `detectors` table, recording
/// `command`, with `ins`'s grid.
///
/// # Errors
/// As [`fly_calibration`]; [`EvalError::CalibrationDetector`] from the tuning.
pub fn calibrate_model(
    scenario: &Scenario,
    model: &Model,
    attack: &str,
    nominal: usize,
    attacked: usize,
    ins_false_alarm: usize,
    command: String,
) -> Result<(DetectorCalibration, calibrate::InsTuning), EvalError> {
    let (cal, _) = model_inputs(model, None)?;
    let data = fly_calibration(
        scenario,
        model,
        cal,
        attack,
        nominal,
        attacked,
        InsConfig::default(),
    )?;
    let (ins, tuning) = ins_params(scenario, model, attack, nominal, attacked, ins_false_alarm)?;
    let table = detector_calibration(&data, Some(ins), model, attack, command)
        .map_err(EvalError::CalibrationDetector)?;
    Ok((table, tuning))
}

/// Whether the `ins` entry of `table` has the μ0, σ0 this run measured on its own
/// nominal calibration flights (flown with the table's R), to a relative 1e-12
/// (model.json's decimal floats may parse back an ulp away): `eval` warns when not.
#[must_use]
pub fn ins_table_agrees(data: &CalibrationData, table: &DetectorCalibration) -> bool {
    let (mu0, sigma0) = ins_stats(&data.nominal_ins);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs());
    table
        .ins
        .is_some_and(|p| close(p.mu0, mu0) && close(p.sigma0, sigma0))
}

/// Whether `specs`' `bocpd_dq` is the one `table` describes (same numbers, to the
/// bit): `eval` warns when the model's table is stale against its own calibration.
#[must_use]
pub fn table_agrees(specs: &[DetectorSpec], table: &DetectorCalibration) -> bool {
    let want = DetectorSpec::bocpd_dq(&table.bocpd_dq);
    let key = |s: &DetectorSpec| match s {
        DetectorSpec::BocpdDeltaQ {
            mu0,
            sigma0,
            obs_var_scale,
            cfg,
        } => Some((
            mu0.to_bits(),
            sigma0.to_bits(),
            obs_var_scale.to_bits(),
            cfg.hazard.to_bits(),
            cfg.tau,
            cfg.warmup,
        )),
        _ => None,
    };
    specs
        .iter()
        .find(|s| s.label() == "bocpd_dq")
        .and_then(key)
        .is_some_and(|k| Some(k) == key(&want))
}

/// The detectors of a run in the table's order — `bocpd` (the model's μ0,
/// σ0), `lstm_ae` (when given), `page_hinkley`, `threshold` (its gate σ the
/// per-axis RMS of the nominal innovation), `bocpd_dq` (μ0, σ0 of the nominal
/// Δq, tuned on the calibration flights), `bocpd_innovation` (μ0, σ0 of the
/// nominal innovation), then `ins` (from `table`'s `ins` entry, tuned by `driftguard
/// calibrate`) and the any-of `bocpd_dq|ins` when the table has it — and the
/// `bocpd_dq` tuning.
///
/// # Errors
/// [`DetectError`] for statistics the tuning's detectors refuse.
pub fn detector_specs(
    cal: Calibration,
    data: &CalibrationData,
    lstm: Option<LstmAe>,
    table: Option<&DetectorCalibration>,
) -> Result<(Vec<DetectorSpec>, Tuning), DetectError> {
    let innov = &data.innovation_m;
    let (imu, isd) = calibration_stats(innov);
    // The innovation gate's σ: the per-axis RMS of the nominal innovation
    // (calibration flights), so the 5σ gate is 5 × the measured noise.
    let gate_sigma_m = (innov.iter().map(|x| x * x).sum::<f64>() / innov.len().max(1) as f64 / 3.0)
        .sqrt()
        .max(1e-3);
    let threshold = ThresholdConfig {
        sigma_m: gate_sigma_m,
        ..ThresholdConfig::default()
    };
    let paper_cfg = crate::monitor::paper_config();
    let mut specs = vec![DetectorSpec::paper_bocpd(cal)];
    if let Some(l) = lstm {
        specs.push(DetectorSpec::LstmAe(Box::new(l)));
    }
    specs.push(DetectorSpec::PageHinkley(PageHinkleyConfig::default()));
    specs.push(DetectorSpec::Threshold(threshold));
    let (dq, tuning) = bocpd_dq_params(data)?;
    specs.push(DetectorSpec::bocpd_dq(&dq));
    specs.push(DetectorSpec::BocpdInnovation {
        mu0: imu,
        sigma0: isd,
        cfg: paper_cfg,
    });
    if let Some(ins) = table.and_then(|t| t.ins.as_ref()) {
        specs.push(DetectorSpec::bocpd_ins(ins));
        specs.push(DetectorSpec::AnyOf);
    }
    Ok((specs, tuning))
}

/// The configuration of a run with first test seed `seed` over `specs`.
/// Nominal flights default to 800 (≥ 10 h: a nominal flight lasts ~ 230
/// ticks) and are never fewer than the attacked episodes; the paper's table
/// uses the first 20 attacked episodes.
///
/// # Errors
/// [`EvalError::UnknownPrimary`] if `opts.primary` names none of `specs`.
pub fn eval_config(
    opts: &RunOptions,
    seed: u64,
    specs: &[DetectorSpec],
    scenario: &Scenario,
    model: &Model,
    tuning: Tuning,
) -> Result<EvalConfig, EvalError> {
    let seeds = model.meta.seeds;
    let nominal_flights = opts.nominal_flights.unwrap_or(800).max(opts.episodes);
    let cfg = EvalConfig {
        episodes: opts.episodes,
        seed,
        attack: opts.attack.clone(),
        nominal_flights,
        sweep_episodes: opts.sweep_episodes,
        rates_m_s: opts.rates_m_s.clone(),
        durations_steps: opts.durations_steps.clone(),
        primary: opts.primary.clone(),
        paper_episodes: 20.min(opts.episodes),
        detectors: specs
            .iter()
            .map(|s| (s.label().to_string(), s.describe()))
            .collect(),
        scenario: scenario.source_name.clone(),
        model: model.meta.command.clone(),
        seed_ranges: [seeds.train_base, seeds.calibration_base, seeds.test_base],
        calibration_flights: opts.calibration_flights,
        calibration_attacked: opts.calibration_attacked,
        tuning: Some(tuning),
        ins_gnss_r_m: specs
            .iter()
            .any(|s| s.label() == "ins")
            .then_some(())
            .and(model.meta.detectors.as_ref())
            .and_then(|t| t.ins)
            .map(|p| [p.gnss_r_horizontal_m, p.gnss_r_vertical_m]),
    };
    if !specs.iter().any(|s| s.label() == cfg.primary) {
        return Err(EvalError::UnknownPrimary {
            primary: cfg.primary,
            have: specs.iter().map(|s| s.label().to_string()).collect(),
        });
    }
    Ok(cfg)
}

#[cfg(test)]
mod measure {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]
    use super::*;

    /// `cargo test --release --lib eval::pipeline::measure -- --ignored --nocapture`
    /// (`INS_DESIGN_NOMINAL=800` for the nominal count `calibrate` now uses):
    /// candidate shadow designs (lifetime W, count N, minimum compared age, the
    /// attitude σ's considered; the largest statistic over the shadows that old) on
    /// CALIBRATION seeds only (a design aid, not a test): each design's `ins` grid
    /// search as `calibrate` runs it (R = 1 m / 4 m), then, at its chosen point, the
    /// fraction of 1, 2 and 0.5 m/s drags and altitude drifts (50 flights each, seeds
    /// from the calibration base) detected within 50 and 100 ticks of the onset, and
    /// the nominal statistic's largest value (`docs/measurements.md`).
    #[test]
    #[ignore]
    fn ins_shadow_designs_on_calibration_seeds() {
        let model = Model::shipped().unwrap();
        let scenario = Scenario::paper().unwrap();
        let base = model.meta.seeds.calibration_base;
        assert!(base >= 900_000_000);
        let r = ins_with_r(1.0, 4.0);
        // (W s, N, A s, tilt σ deg, yaw σ deg): the attitude σ's are the
        // consider term of `InsConfig::attitude_*_sigma_rad` (0 = off).
        let designs: [(u64, usize, u64, f64, f64); 6] = [
            (12, 2, 6, 0.0, 0.0),
            (32, 4, 6, 0.0, 0.0),
            (32, 4, 6, 0.1, 1.0),
            (32, 4, 6, 0.2, 2.0),
            (40, 5, 6, 0.1, 1.0),
            (24, 3, 6, 0.1, 1.0),
        ];
        let n_nominal: usize = std::env::var("INS_DESIGN_NOMINAL")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(200);
        let n_eval = 50;
        std::thread::scope(|sc| {
            let hs: Vec<_> = designs
                .iter()
                .map(|&(w, n, a, tilt_deg, yaw_deg)| {
                    let (scenario, model) = (&scenario, &model);
                    sc.spawn(move || {
                        let cfg = InsConfig {
                            window_us: w * 1_000_000,
                            shadow_count: n,
                            min_age_us: a * 1_000_000,
                            compare: crate::monitor::ins::ShadowCompare::Largest,
                            attitude_tilt_sigma_rad: tilt_deg.to_radians(),
                            attitude_yaw_sigma_rad: yaw_deg.to_radians(),
                            ..r
                        };
                        let series =
                            fly_ins_calibration(scenario, model, "drift", n_nominal, 50, 0, cfg)
                                .unwrap();
                        let (mu0, sigma0) = ins_stats(&series.nominal);
                        let t = calibrate::grid_search(
                            &calibrate::INS_GRID,
                            mu0,
                            sigma0,
                            &series.nominal,
                            &series.attacked,
                        )
                        .unwrap();
                        let c = t.choice().unwrap().clone();
                        let p = calibrate::Point {
                            mu0,
                            sigma0,
                            obs_var_scale: c.obs_var_scale,
                            prior_var_scale: c.prior_var_scale,
                            hazard: c.hazard,
                            warmup: calibrate::INS_WARMUP,
                            rising: calibrate::INS_GRID.rising,
                        };
                        let nom_max = series
                            .nominal
                            .iter()
                            .flatten()
                            .copied()
                            .filter(|x| x.is_finite())
                            .fold(0.0, f64::max);
                        let specs = [DetectorSpec::AnyOf];
                        let mut line = format!(
                            "W {w} N {n} min_age {a} att {tilt_deg}/{yaw_deg} deg, {n_nominal} nominal: mu0 {mu0:.3} sigma0 {sigma0:.3} nominal max {nom_max:.2} | chosen H {} c {} k {} false {}+{} detected {}/{} median {:?}",
                            c.hazard,
                            c.obs_var_scale,
                            c.prior_var_scale,
                            c.nominal_false_alarm_flights,
                            c.attacked_false_alarms,
                            c.detected,
                            t.attacked_flights,
                            c.median_delay_steps
                        );
                        for (name, attack, speed) in [
                            ("cv1", AttackKind::ConstVelocity, Some(1.0)),
                            ("cv2", AttackKind::ConstVelocity, Some(2.0)),
                            ("cv0.5", AttackKind::ConstVelocity, Some(0.5)),
                            ("alt", AttackKind::Altitude, None),
                        ] {
                            let mut s = scenario.clone();
                            if let Some(sp) = speed {
                                let v = s.attack.velocity_enu_m_s;
                                let nv = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                                s.attack.velocity_enu_m_s = v.map(|x| x / nv * sp);
                            }
                            let (mut within, mut within100, mut det, mut early) = (0, 0, 0, 0);
                            for j in 0..n_eval {
                                let tr =
                                    fly_one(&s, model, &specs, Some(attack), base + j as u64, cfg)
                                        .unwrap();
                                let a = calibrate::first_alarm(
                                    &tr.ins_statistic,
                                    calibrate::SeriesKind::Levels,
                                    &p,
                                )
                                .unwrap();
                                match (a, tr.onset_step) {
                                    (Some(a), Some(o)) if a >= o => {
                                        det += 1;
                                        if a - o <= 50 {
                                            within += 1;
                                        }
                                        if a - o <= 100 {
                                            within100 += 1;
                                        }
                                    }
                                    (Some(_), _) => early += 1,
                                    _ => {}
                                }
                            }
                            line.push_str(&format!(
                                " | {name}: det {det} <=50 {within} <=100 {within100} early {early}"
                            ));
                        }
                        line
                    })
                })
                .collect();
            for h in hs {
                println!("{}", h.join().unwrap());
            }
        });
    }
}
