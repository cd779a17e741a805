//! The one detector factory: what the tick runs, each detector on its signal
//! ([`Signal`]: q, Δq or the position innovation), built from a [`DetectorSpec`].
//! The daemon, `replay`, `rehearse` and `eval` all build their detectors here.
//!
//! The paper's four (Fig 5): `bocpd` (Algorithm 1 on q with μ0, σ0 from the model's
//! nominal calibration), `lstm_ae` (Malhotra et al., trained on nominal q of
//! calibration seeds), `page_hinkley` (River's defaults, on q) and `threshold` (the
//! receiver's χ² test at P_fa = 1e-3 plus a 5σ position-innovation gate). Beyond the
//! paper, labelled as such: `bocpd_dq`, the same BOCPD on the critic's increment
//! Δq_t = q_t − q_{t−1} (nominal q climbs steadily towards the goal, so its level is
//! not stationary but its increment nearly is), with μ0, σ0 of Δq measured and its
//! hazard and variance inflation tuned on calibration seeds only; and
//! `bocpd_innovation`, the same BOCPD on the kinematic innovation
//! |P̂_t − (P̂_{t−1} + dt·ū_{t−1})| with μ0, σ0 measured on nominal calibration
//! flights only.
//!
//! The monitor's set ([`monitor_specs`]) takes `bocpd_dq`'s parameters from the
//! model's files (the `detectors` table of `model.json`, written by `driftguard
//! calibrate` with the seeds it used), never from code constants: a model without
//! that table cannot build `bocpd_dq`, and a monitor whose primary is `bocpd_dq`
//! then refuses to start ([`FactoryError::Uncalibrated`]). `ins` and the latched
//! any-of `bocpd_dq|ins` join the set when the table has its `ins` entry (μ0, σ0,
//! the BOCPD settings and the aided filter's GNSS R, all from calibration seeds;
//! [`ins_config`] gives the check's R); the default primary is then the any-of,
//! else `bocpd_dq` ([`primary_index`]).

use crate::agent::{BocpdParams, Calibration, DetectorCalibration, InsParams};
use crate::detect::bocpd::BocpdConfig;
use crate::detect::lstm_ae::LstmAe;
use crate::detect::page_hinkley::PageHinkleyConfig;
use crate::detect::{
    Bocpd, DetectError, Detector, GaussianKnownVariance, PageHinkley, SignalThreshold,
    ThresholdConfig,
};

/// The scalar a detector watches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// The critic's value q_t (the paper's signal).
    Q,
    /// The position innovation |P̂_t − (P̂_{t−1} + dt·ū_{t−1})|, metres.
    Innovation,
    /// The critic's value increment Δq_t = q_t − q_{t−1} (NaN on the first
    /// processed tick). Beyond the paper: nominal q climbs steadily towards
    /// the goal, so its level is non-stationary while its increment is not.
    DeltaQ,
    /// The `ins` check's statistic s_t (the GNSS fix against the unaided inertial
    /// shadow and the baro, [`super::ins::InsCheck`]); NaN while unavailable.
    /// Beyond the paper.
    Ins,
    /// 1 once any of [`ANY_OF_MEMBERS`] (the slots before this one) has alarmed,
    /// else 0: the latched any-of.
    AnyOf,
}

impl Signal {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Signal::Q => "q",
            Signal::Innovation => "innovation",
            Signal::DeltaQ => "delta_q",
            Signal::Ins => "ins",
            Signal::AnyOf => "any_of",
        }
    }
}

/// One configured detector: a stable label, its signal, the detector.
pub struct DetectorSlot {
    /// Label in the decision log and tables (`bocpd`, `page_hinkley`, …).
    pub label: &'static str,
    /// What its `Sample::value` is.
    pub signal: Signal,
    /// The detector (also given the fix's [`crate::detect::GnssDiagnostics`]).
    pub detector: Box<dyn Detector + Send>,
}

impl std::fmt::Debug for DetectorSlot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DetectorSlot")
            .field("label", &self.label)
            .field("signal", &self.signal)
            .field("detector", &self.detector.name())
            .finish()
    }
}

impl DetectorSlot {
    /// A slot.
    pub fn new(label: &'static str, signal: Signal, detector: Box<dyn Detector + Send>) -> Self {
        Self {
            label,
            signal,
            detector,
        }
    }
}

/// Detector overrides; `None` = the tick's default (the paper's configuration).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DetectorOverrides {
    /// Label of the detector whose first alarm latches; `None` = the default primary
    /// ([`DEFAULT_PRIMARY`]). Checked against the detectors when the
    /// monitor is built.
    pub primary: Option<String>,
    /// BOCPD constant hazard H ∈ (0, 1).
    pub hazard: Option<f64>,
    /// Alarm when the MAP run length l̂_t ≤ τ.
    pub tau: Option<u64>,
    /// Ticks before BOCPD may alarm.
    pub warmup: Option<u64>,
}

/// BOCPD's constant hazard in the paper's configuration (the paper gives no
/// value; 1/100 per tick = an expected run of 20 s at 5 Hz).
pub const PAPER_HAZARD: f64 = 0.01;
/// BOCPD's alarm threshold τ on the MAP run length (l̂_t ≤ τ).
pub const PAPER_TAU: u64 = 10;
/// Ticks before BOCPD may alarm.
pub const PAPER_WARMUP: u64 = 50;

/// The paper's BOCPD settings: hazard [`PAPER_HAZARD`], alarm l̂_t ≤ [`PAPER_TAU`]
/// after [`PAPER_WARMUP`] ticks, default pruning.
#[must_use]
pub fn paper_config() -> BocpdConfig {
    BocpdConfig {
        hazard: PAPER_HAZARD,
        tau: PAPER_TAU,
        warmup: PAPER_WARMUP,
        ..BocpdConfig::default()
    }
}

/// The label of the detector that drives the response by default: the latched
/// any-of of `bocpd_dq` and `ins` (the paper's `bocpd` on q never alarms with the
/// shipped model, q's level is not stationary; `bocpd_dq` misses slow drags that
/// `ins` catches: README, "Results").
pub const DEFAULT_PRIMARY: &str = ANY_OF_LABEL;

/// The default primary when the model's table has no `ins` entry (the any-of
/// cannot be built): `bocpd_dq`.
pub const FALLBACK_PRIMARY: &str = "bocpd_dq";

/// The members of the latched any-of: `bocpd_dq` on Δq and `ins` on the
/// inertial statistic.
pub const ANY_OF_MEMBERS: [&str; 2] = ["bocpd_dq", "ins"];

/// The any-of's label.
pub const ANY_OF_LABEL: &str = "bocpd_dq|ins";

/// The latched any-of: alarms from the tick its input is 1 (a member has alarmed).
#[derive(Debug, Clone, Default)]
pub struct LatchedAnyOf {
    latched: bool,
}

impl Detector for LatchedAnyOf {
    fn update(&mut self, sample: &crate::detect::Sample) -> crate::detect::Verdict {
        self.latched |= sample.value.is_finite() && sample.value > 0.5;
        crate::detect::Verdict {
            alarm: self.latched,
            skipped: None,
            diagnostics: crate::detect::Diagnostics::None,
        }
    }

    fn reset(&mut self) {
        self.latched = false;
    }

    fn name(&self) -> &'static str {
        "any-of"
    }
}

/// How to build one detector (a fresh detector per flight: slots are not `Clone`).
#[derive(Debug, Clone)]
pub enum DetectorSpec {
    /// The paper's BOCPD on q: prior N(μ0, σ0²) and observation variance σ0² from
    /// the model's nominal calibration, with `cfg` ([`paper_config`] unless
    /// overridden).
    PaperBocpd {
        /// The model's nominal q statistics.
        cal: Calibration,
        /// BOCPD settings.
        cfg: BocpdConfig,
    },
    /// Page-Hinkley on q.
    PageHinkley(PageHinkleyConfig),
    /// χ² + innovation gate.
    Threshold(ThresholdConfig),
    /// The LSTM autoencoder on q (a trained prototype, cloned per flight).
    LstmAe(Box<LstmAe>),
    /// BOCPD (known variance) on Δq, calibrated on nominal calibration
    /// flights: prior N(mu0, sigma0²), observation variance obs_var_scale·sigma0².
    BocpdDeltaQ {
        /// Mean of the nominal Δq.
        mu0: f64,
        /// Its standard deviation.
        sigma0: f64,
        /// c in obs_var = c·σ0² (tuned on calibration seeds).
        obs_var_scale: f64,
        /// BOCPD settings.
        cfg: BocpdConfig,
    },
    /// The latched any-of of [`ANY_OF_MEMBERS`], label [`ANY_OF_LABEL`]; must come
    /// after its members in the set.
    AnyOf,
    /// BOCPD (known variance) on the `ins` statistic s_t (GNSS against the
    /// unaided inertial shadow and the baro), calibrated on calibration flights:
    /// prior N(mu0, sigma0²), observation variance obs_var_scale·sigma0². Skips
    /// the ticks where the check is unavailable (NaN). Beyond the paper.
    BocpdIns {
        /// Mean of the nominal statistic.
        mu0: f64,
        /// Its standard deviation.
        sigma0: f64,
        /// c in obs_var = c·σ0² (tuned on calibration seeds).
        obs_var_scale: f64,
        /// k in var0 = k·σ0² (tuned on calibration seeds).
        prior_var_scale: f64,
        /// BOCPD settings.
        cfg: BocpdConfig,
        /// Alarm only on a rise above mu0 ([`crate::detect::Rising`]).
        rising: bool,
        /// Watch ln(s + offset) rather than s ([`crate::detect::LogScale`]).
        log_offset: Option<f64>,
    },
    /// BOCPD (known variance) on the innovation, calibrated on nominal
    /// calibration flights: prior N(mu0, sigma0²), observation variance sigma0².
    BocpdInnovation {
        /// Mean of the nominal innovation, metres.
        mu0: f64,
        /// Its standard deviation, metres.
        sigma0: f64,
        /// BOCPD settings.
        cfg: BocpdConfig,
    },
}

impl DetectorSpec {
    /// The paper's BOCPD on q with the paper's settings.
    #[must_use]
    pub fn paper_bocpd(cal: Calibration) -> Self {
        Self::PaperBocpd {
            cal,
            cfg: paper_config(),
        }
    }

    /// `bocpd_dq` from a calibrated parameter set.
    #[must_use]
    pub fn bocpd_dq(p: &BocpdParams) -> Self {
        Self::BocpdDeltaQ {
            mu0: p.mu0,
            sigma0: p.sigma0,
            obs_var_scale: p.obs_var_scale,
            cfg: BocpdConfig {
                hazard: p.hazard,
                tau: p.tau,
                warmup: p.warmup,
                ..BocpdConfig::default()
            },
        }
    }

    /// `ins` from a calibrated parameter set.
    #[must_use]
    pub fn bocpd_ins(p: &InsParams) -> Self {
        Self::BocpdIns {
            mu0: p.mu0,
            sigma0: p.sigma0,
            obs_var_scale: p.obs_var_scale,
            prior_var_scale: p.prior_var_scale,
            cfg: BocpdConfig {
                hazard: p.hazard,
                tau: p.tau,
                warmup: p.warmup,
                ..BocpdConfig::default()
            },
            rising: p.rising,
            log_offset: p.log_offset,
        }
    }

    /// The label used in tables and the decision log.
    pub fn label(&self) -> &'static str {
        match self {
            DetectorSpec::PaperBocpd { .. } => "bocpd",
            DetectorSpec::PageHinkley(_) => "page_hinkley",
            DetectorSpec::Threshold(_) => "threshold",
            DetectorSpec::LstmAe(_) => "lstm_ae",
            DetectorSpec::BocpdInnovation { .. } => "bocpd_innovation",
            DetectorSpec::BocpdDeltaQ { .. } => "bocpd_dq",
            DetectorSpec::BocpdIns { .. } => "ins",
            DetectorSpec::AnyOf => ANY_OF_LABEL,
        }
    }

    /// Is this one of the paper's four?
    pub fn in_paper(&self) -> bool {
        !matches!(
            self,
            DetectorSpec::BocpdInnovation { .. }
                | DetectorSpec::BocpdDeltaQ { .. }
                | DetectorSpec::BocpdIns { .. }
                | DetectorSpec::AnyOf
        )
    }

    /// Its parameters in words, for metrics.md.
    pub fn describe(&self) -> String {
        match self {
            DetectorSpec::PaperBocpd { cal: c, cfg } => format!(
                "BOCPD on q, Gaussian known variance: mu0 = {:.4}, var0 = obs_var = sigma0^2 = {:.4}^2 (model calibration: {} ticks of {} nominal episodes from seed {}), hazard {}, alarm MAP run length <= {} after {} ticks",
                c.mu0,
                c.sigma0,
                c.samples,
                c.episodes,
                c.seed_base,
                cfg.hazard,
                cfg.tau,
                cfg.warmup
            ),
            DetectorSpec::PageHinkley(p) => format!(
                "Page-Hinkley on q (River defaults): min_instances {}, delta {}, threshold {}, alpha {}, mode {:?}",
                p.min_instances, p.delta, p.threshold, p.alpha, p.mode
            ),
            DetectorSpec::Threshold(t) => format!(
                "chi2 residual test P_fa {} (N-4 dof) + innovation gate k = {} x sigma = {} m",
                t.p_fa, t.gate_k, t.sigma_m
            ),
            DetectorSpec::LstmAe(l) => {
                let m = l.meta();
                format!(
                    "LSTM autoencoder on q: window {}, hidden {}, threshold err_mean + {} x err_std = {:.5} ({})",
                    m.config.window, m.config.hidden, m.config.k_sigma, m.threshold, m.provenance
                )
            }
            DetectorSpec::BocpdDeltaQ {
                mu0,
                sigma0,
                obs_var_scale,
                cfg,
            } => format!(
                "BEYOND THE PAPER: BOCPD on the critic's increment dq_t = q_t - q_(t-1), mu0 = {mu0:.5}, var0 = {sigma0:.5}^2, obs_var = {obs_var_scale} x var0 (nominal calibration flights; hazard and the inflation tuned on calibration seeds, see the tuning table), hazard {}, alarm MAP run length <= {} after {} ticks",
                cfg.hazard, cfg.tau, cfg.warmup
            ),
            DetectorSpec::AnyOf => "BEYOND THE PAPER: the latched any-of of bocpd_dq and ins (alarm from the first tick either has alarmed)".to_owned(),
            DetectorSpec::BocpdIns {
                mu0,
                sigma0,
                obs_var_scale,
                prior_var_scale,
                cfg,
                rising,
                log_offset,
            } => format!(
                "BEYOND THE PAPER: BOCPD on the ins statistic (RMS normalised residual of the GNSS fix against an unaided inertial shadow, and of the GNSS height against the baro), mu0 = {mu0:.4}, var0 = {prior_var_scale} x {sigma0:.4}^2, obs_var = {obs_var_scale} x {sigma0:.4}^2 (nominal calibration flights; the aided filter's GNSS R, hazard, inflation and prior width tuned on calibration seeds: the model's detectors table), hazard {}, alarm MAP run length <= {} after {} ticks{}; skipped while the check is unavailable",
                cfg.hazard,
                cfg.tau,
                cfg.warmup,
                if *rising {
                    " and the run's mean above mu0 (a rise)"
                } else {
                    ""
                }
            ) + &log_offset.map_or_else(String::new, |o| format!("; on ln(s + {o})")),
            DetectorSpec::BocpdInnovation { mu0, sigma0, cfg } => format!(
                "BEYOND THE PAPER: BOCPD on the position innovation, mu0 = {mu0:.4} m, var0 = obs_var = {sigma0:.4}^2 m^2 (nominal calibration flights), hazard {}, alarm MAP run length <= {} after {} ticks",
                cfg.hazard, cfg.tau, cfg.warmup
            ),
        }
    }

    /// A fresh detector.
    ///
    /// # Errors
    /// [`DetectError`] for invalid parameters.
    pub fn build(&self) -> Result<DetectorSlot, DetectError> {
        let label = self.label();
        let gaussian_k = |mu0: f64, sigma0: f64, k: f64, obs_var_scale: f64, cfg: BocpdConfig| {
            let var = sigma0 * sigma0;
            Bocpd::new(
                GaussianKnownVariance::new(mu0, k * var, obs_var_scale * var)?,
                cfg,
            )
        };
        let gaussian = |mu0: f64, sigma0: f64, obs_var_scale: f64, cfg: BocpdConfig| {
            gaussian_k(mu0, sigma0, 1.0, obs_var_scale, cfg)
        };
        Ok(match self {
            DetectorSpec::PaperBocpd { cal, cfg } => DetectorSlot::new(
                label,
                Signal::Q,
                Box::new(gaussian(cal.mu0, cal.sigma0, 1.0, *cfg)?),
            ),
            DetectorSpec::PageHinkley(p) => {
                DetectorSlot::new(label, Signal::Q, Box::new(PageHinkley::new(*p)?))
            }
            DetectorSpec::Threshold(t) => DetectorSlot::new(
                label,
                Signal::Innovation,
                Box::new(SignalThreshold::new(*t)?),
            ),
            DetectorSpec::LstmAe(l) => {
                DetectorSlot::new(label, Signal::Q, Box::new(l.as_ref().clone()))
            }
            DetectorSpec::BocpdDeltaQ {
                mu0,
                sigma0,
                obs_var_scale,
                cfg,
            } => DetectorSlot::new(
                label,
                Signal::DeltaQ,
                Box::new(gaussian(*mu0, *sigma0, *obs_var_scale, *cfg)?),
            ),
            DetectorSpec::AnyOf => {
                DetectorSlot::new(label, Signal::AnyOf, Box::new(LatchedAnyOf::default()))
            }
            DetectorSpec::BocpdIns {
                mu0,
                sigma0,
                obs_var_scale,
                prior_var_scale,
                cfg,
                rising,
                log_offset,
            } => {
                let inner = gaussian_k(*mu0, *sigma0, *prior_var_scale, *obs_var_scale, *cfg)?;
                let d: Box<dyn crate::detect::Detector + Send> = match (*rising, *log_offset) {
                    (true, None) => Box::new(crate::detect::Rising::new(
                        inner,
                        *mu0,
                        crate::detect::rising::window_for_tau(cfg.tau),
                    )),
                    (true, Some(o)) => Box::new(crate::detect::LogScale::new(
                        crate::detect::Rising::new(
                            inner,
                            *mu0,
                            crate::detect::rising::window_for_tau(cfg.tau),
                        ),
                        o,
                    )),
                    (false, None) => Box::new(inner),
                    (false, Some(o)) => Box::new(crate::detect::LogScale::new(inner, o)),
                };
                DetectorSlot::new(label, Signal::Ins, d)
            }
            DetectorSpec::BocpdInnovation { mu0, sigma0, cfg } => DetectorSlot::new(
                label,
                Signal::Innovation,
                Box::new(gaussian(*mu0, *sigma0, 1.0, *cfg)?),
            ),
        })
    }
}

/// Build every spec.
///
/// # Errors
/// The first [`DetectError`].
pub fn build_all(specs: &[DetectorSpec]) -> Result<Vec<DetectorSlot>, DetectError> {
    specs.iter().map(DetectorSpec::build).collect()
}

/// Why the monitor's detector set cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FactoryError {
    /// The detector needs the model's `detectors` table, which is absent.
    #[error(
        "detector {detector} needs the model's detector calibration (the `detectors` table of model.json), which this model lacks"
    )]
    Uncalibrated {
        /// The detector.
        detector: String,
    },
    /// The primary names no detector of the set.
    #[error("no detector {primary:?} (have {have:?})")]
    UnknownPrimary {
        /// The label asked for.
        primary: String,
        /// The labels there are.
        have: Vec<String>,
    },
}

/// The labels that need the model's `detectors` table.
pub const CALIBRATED_LABELS: [&str; 3] = ["bocpd_dq", "ins", ANY_OF_LABEL];

/// The monitor's detector set for a model: `bocpd` (the paper's, on q, with
/// `overrides`' hazard, τ and warm-up), `page_hinkley` (River defaults, on q),
/// `threshold` (χ² + 5σ innovation gate with σ = 1 m), then `bocpd_dq` (on Δq,
/// from the model's `detectors` table, when it has one), then `ins` and the latched
/// any-of `bocpd_dq|ins` (when the table has its `ins` entry).
#[must_use]
pub fn monitor_specs(
    cal: Calibration,
    table: Option<&DetectorCalibration>,
    overrides: &DetectorOverrides,
) -> Vec<DetectorSpec> {
    let mut cfg = paper_config();
    if let Some(h) = overrides.hazard {
        cfg.hazard = h;
    }
    if let Some(t) = overrides.tau {
        cfg.tau = t;
    }
    if let Some(w) = overrides.warmup {
        cfg.warmup = w;
    }
    let mut v = vec![
        DetectorSpec::PaperBocpd { cal, cfg },
        DetectorSpec::PageHinkley(PageHinkleyConfig::default()),
        DetectorSpec::Threshold(ThresholdConfig::default()),
    ];
    if let Some(t) = table {
        v.push(DetectorSpec::bocpd_dq(&t.bocpd_dq));
        if let Some(ins) = &t.ins {
            v.push(DetectorSpec::bocpd_ins(ins));
            v.push(DetectorSpec::AnyOf);
        }
    }
    v
}

/// The IMU rate `ins` is calibrated at, Hz (the eval's feed, 50 Hz as the daemon
/// requests it, lossless).
pub const INS_CALIBRATED_IMU_RATE_HZ: u32 = 50;

/// The `ins` check's settings for a model: the defaults with the aided filter's
/// GNSS R and the shadow design from the table's `ins` entry (the defaults when
/// it has none; a table without a design was measured with
/// [`super::ins::InsShadowDesign::LEGACY`]), and — when
/// the table has it — the check available only at ≥ 80 % of the IMU rate the
/// statistic's μ0, σ0 were measured at ([`INS_CALIBRATED_IMU_RATE_HZ`]): a stream
/// losing more samples integrates over gaps the calibration never saw (30 % link
/// loss each way gave a false alarm on a nominal flight, `tests/link_quality.rs`).
#[must_use]
pub fn ins_config(table: Option<&DetectorCalibration>) -> super::ins::InsConfig {
    table
        .and_then(|t| t.ins.as_ref())
        .map_or_else(super::ins::InsConfig::default, |p| {
            ins_with_r(p.gnss_r_horizontal_m, p.gnss_r_vertical_m).with_shadows(&p.shadows)
        })
}

/// The check as `driftguard calibrate` flies it and the monitor runs it: the
/// aided filter's GNSS 1σ `r_h_m` horizontal, `r_v_m` vertical, available at ≥ 80 %
/// of [`INS_CALIBRATED_IMU_RATE_HZ`], the rest the defaults.
#[must_use]
pub fn ins_with_r(r_h_m: f64, r_v_m: f64) -> super::ins::InsConfig {
    let d = super::ins::InsConfig::default();
    super::ins::InsConfig {
        aiding_sigma_h_m: r_h_m,
        aiding_sigma_v_m: r_v_m,
        min_rate_hz: d.min_rate_hz.max(INS_CALIBRATED_IMU_RATE_HZ * 4 / 5),
        ..d
    }
}

/// Why the default primary is not [`DEFAULT_PRIMARY`] for this set, in one line
/// (`None` when it is, or when a primary was chosen explicitly).
#[must_use]
pub fn primary_note(specs: &[DetectorSpec], overrides: &DetectorOverrides) -> Option<String> {
    (overrides.primary.is_none()
        && !specs.iter().any(|s| s.label() == DEFAULT_PRIMARY)
        && specs.iter().any(|s| s.label() == FALLBACK_PRIMARY))
    .then(|| {
        format!(
            "the model's detectors table has no `ins` entry: running without ins, primary {FALLBACK_PRIMARY} (run `driftguard calibrate --model DIR` to add it)"
        )
    })
}

/// The index of the primary (`overrides.primary`, else [`DEFAULT_PRIMARY`], else —
/// the set has no `ins` — [`FALLBACK_PRIMARY`], see [`primary_note`]) in `specs`.
///
/// # Errors
/// [`FactoryError::Uncalibrated`] when the primary is a calibrated detector the set
/// lacks (the model has no `detectors` table), [`FactoryError::UnknownPrimary`] for
/// any other label not in the set.
pub fn primary_index(
    specs: &[DetectorSpec],
    overrides: &DetectorOverrides,
) -> Result<usize, FactoryError> {
    let primary = match overrides.primary.as_deref() {
        Some(p) => p,
        None if specs.iter().any(|s| s.label() == DEFAULT_PRIMARY) => DEFAULT_PRIMARY,
        None => FALLBACK_PRIMARY,
    };
    if let Some(i) = specs.iter().position(|s| s.label() == primary) {
        return Ok(i);
    }
    if CALIBRATED_LABELS.contains(&primary) {
        return Err(FactoryError::Uncalibrated {
            detector: primary.to_owned(),
        });
    }
    Err(FactoryError::UnknownPrimary {
        primary: primary.to_owned(),
        have: specs.iter().map(|s| s.label().to_owned()).collect(),
    })
}

/// The monitor's detectors for a model, built ([`monitor_specs`] with no overrides).
///
/// # Errors
/// [`DetectError`] if a detector's parameters are invalid.
pub fn standard_detectors(
    cal: Calibration,
    table: Option<&DetectorCalibration>,
) -> Result<Vec<DetectorSlot>, DetectError> {
    build_all(&monitor_specs(cal, table, &DetectorOverrides::default()))
}

/// The index of the detector labelled `label`.
pub fn detector_index(slots: &[DetectorSlot], label: &str) -> Option<usize> {
    slots.iter().position(|s| s.label == label)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cal() -> Calibration {
        Calibration {
            mu0: -20.0,
            sigma0: 18.0,
            samples: 100,
            episodes: 2,
            seed_base: 900_000_000,
            success_rate: 1.0,
        }
    }

    fn table() -> DetectorCalibration {
        DetectorCalibration {
            command: "test".to_owned(),
            seed_base: 900_000_000,
            nominal_flights: 2,
            attacked_flights: 1,
            attack: "drift".to_owned(),
            bocpd_dq: BocpdParams {
                mu0: 0.27,
                sigma0: 0.2,
                obs_var_scale: 1.0,
                hazard: 1e-3,
                tau: PAPER_TAU,
                warmup: PAPER_WARMUP,
            },
            ins: None,
        }
    }

    fn ins_params() -> InsParams {
        InsParams {
            mu0: 1.0,
            sigma0: 0.4,
            obs_var_scale: 2.0,
            prior_var_scale: 16.0,
            hazard: 1e-3,
            tau: PAPER_TAU,
            warmup: 20,
            gnss_r_horizontal_m: 2.0,
            gnss_r_vertical_m: 8.0,
            shadows: crate::agent::model::InsShadowDesign::LEGACY,
            false_alarm_flights: None,
            hover_flights: None,
            rising: false,
            log_offset: None,
        }
    }

    #[test]
    fn with_the_ins_entry_the_set_has_ins_and_the_any_of_as_primary() {
        let mut t = table();
        t.ins = Some(ins_params());
        let specs = monitor_specs(cal(), Some(&t), &DetectorOverrides::default());
        let labels: Vec<&str> = specs.iter().map(DetectorSpec::label).collect();
        assert_eq!(
            labels,
            [
                "bocpd",
                "page_hinkley",
                "threshold",
                "bocpd_dq",
                "ins",
                ANY_OF_LABEL
            ]
        );
        assert_eq!(primary_index(&specs, &DetectorOverrides::default()), Ok(5));
        assert_eq!(primary_note(&specs, &DetectorOverrides::default()), None);
        assert!(matches!(
            &specs[4],
            DetectorSpec::BocpdIns { prior_var_scale, cfg, .. } if *prior_var_scale == 16.0 && cfg.warmup == 20
        ));
        let c = ins_config(Some(&t));
        assert_eq!((c.aiding_sigma_h_m, c.aiding_sigma_v_m), (2.0, 8.0));
        assert_eq!(c.min_rate_hz, 40);
        // The table's shadow design is the one the check runs.
        assert_eq!(
            (c.window_us, c.shadow_count, c.compare),
            (12_000_000, 2, super::super::ins::ShadowCompare::Oldest)
        );
        assert_eq!(c.attitude_yaw_sigma_rad, 0.0);
        let mut p = ins_params();
        p.shadows = crate::agent::model::InsShadowDesign::DEFAULT;
        t.ins = Some(p);
        let c = ins_config(Some(&t));
        assert_eq!((c.window_us, c.shadow_count), (32_000_000, 4));
        assert!((c.attitude_yaw_sigma_rad - 1f64.to_radians()).abs() < 1e-15);
        assert_eq!(
            ins_config(Some(&table())),
            super::super::ins::InsConfig::default()
        );
    }

    #[test]
    fn a_table_without_ins_falls_back_to_bocpd_dq_and_says_so() {
        let t = table();
        let specs = monitor_specs(cal(), Some(&t), &DetectorOverrides::default());
        assert_eq!(primary_index(&specs, &DetectorOverrides::default()), Ok(3));
        assert!(primary_note(&specs, &DetectorOverrides::default()).is_some());
        let any_of = DetectorOverrides {
            primary: Some(ANY_OF_LABEL.to_owned()),
            ..DetectorOverrides::default()
        };
        assert_eq!(
            primary_index(&specs, &any_of),
            Err(FactoryError::Uncalibrated {
                detector: ANY_OF_LABEL.to_owned()
            })
        );
    }

    #[test]
    fn the_monitor_set_has_the_papers_three_and_the_calibrated_primary() {
        let t = table();
        let specs = monitor_specs(cal(), Some(&t), &DetectorOverrides::default());
        let slots = build_all(&specs).unwrap_or_default();
        let labels: Vec<&str> = slots.iter().map(|s| s.label).collect();
        assert_eq!(labels, ["bocpd", "page_hinkley", "threshold", "bocpd_dq"]);
        assert_eq!(primary_index(&specs, &DetectorOverrides::default()), Ok(3));
        assert_eq!(slots[3].signal, Signal::DeltaQ);
        assert_eq!(slots[2].signal, Signal::Innovation);
    }

    #[test]
    fn without_the_table_the_default_primary_is_refused_not_replaced() {
        let specs = monitor_specs(cal(), None, &DetectorOverrides::default());
        assert_eq!(specs.len(), 3);
        assert_eq!(
            primary_index(&specs, &DetectorOverrides::default()),
            Err(FactoryError::Uncalibrated {
                detector: "bocpd_dq".to_owned()
            })
        );
        let paper = DetectorOverrides {
            primary: Some("bocpd".to_owned()),
            ..DetectorOverrides::default()
        };
        assert_eq!(primary_index(&specs, &paper), Ok(0));
        let typo = DetectorOverrides {
            primary: Some("bocdp".to_owned()),
            ..DetectorOverrides::default()
        };
        assert!(matches!(
            primary_index(&specs, &typo),
            Err(FactoryError::UnknownPrimary { .. })
        ));
    }

    #[test]
    fn overrides_reach_the_papers_bocpd_only() {
        let o = DetectorOverrides {
            hazard: Some(0.05),
            tau: Some(3),
            warmup: Some(7),
            primary: None,
        };
        let specs = monitor_specs(cal(), Some(&table()), &o);
        assert!(matches!(
            &specs[0],
            DetectorSpec::PaperBocpd { cfg, .. } if cfg.hazard == 0.05 && cfg.tau == 3 && cfg.warmup == 7
        ));
        assert!(matches!(
            &specs[3],
            DetectorSpec::BocpdDeltaQ { cfg, .. } if cfg.hazard == 1e-3 && cfg.tau == PAPER_TAU
        ));
    }
}
