//! Change detectors behind one trait, run on the same tick ([`crate::monitor`]).
//!
//! Every detector consumes one [`Sample`] per tick and answers a [`Verdict`]:
//! whether it alarms now, and the numbers behind that decision
//! ([`Diagnostics`]) for the decision log and the GCS plots.
//!
//! - [`bocpd`]: Bayesian online change-point detection on the critic's values
//!   q_t, the paper's Algorithm 1 (eq 15–19; Adams & MacKay 2007). Two
//!   conjugate models: known variance (the paper's) and Normal-Gamma.
//! - [`page_hinkley`]: the Page-Hinkley test with River 0.26's semantics.
//! - [`threshold`]: the conventional receiver-side detector: χ² residual test
//!   (RAIM) and a position-innovation gate.
//! - [`lstm_ae`]: the semi-supervised LSTM encoder–decoder (Malhotra et al.),
//!   trained on nominal q windows, alarming on reconstruction error.
//! - [`rising`]: a one-sided alarm for a statistic an attack can only raise
//!   (beyond the paper; `ins`).
//! - [`special`]: ln Γ, the regularized incomplete gamma and the χ² quantile,
//!   which the detectors above need.
//!
//! Invariants shared by all detectors:
//! - A sample whose scalar `value` is not finite (or, for the GNSS detector, a
//!   sample without the diagnostics it needs) leaves the detector's state
//!   untouched and yields a verdict with `skipped` set and no alarm: a bad
//!   input degrades one tick, it never poisons the state with NaN.
//! - `reset` returns the detector to the state it had when it was built.
//! - No allocation per step once buffers have grown (BOCPD reuses its
//!   buffers; the others hold only scalars).

pub mod bocpd;
pub mod fastmath;
pub mod log_scale;
pub mod lstm_ae;
pub mod page_hinkley;
pub mod rising;
pub mod special;
pub mod threshold;

pub use bocpd::{Bocpd, GaussianKnownVariance, NormalGamma};
pub use log_scale::LogScale;
pub use page_hinkley::{PageHinkley, PhMode};
pub use rising::Rising;
pub use threshold::{SignalThreshold, ThresholdConfig};

/// What the receiver reports about one GNSS fix, plus the kinematic context
/// the innovation gate needs. Positions in local ENU metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnssDiagnostics {
    /// The receiver's χ² statistic Σ δ_i² / σ² of its post-fit residuals
    /// (eq 3 at convergence), with `sats − 4` degrees of freedom.
    pub chi2: f64,
    /// Satellites used in the fix (N).
    pub sats: usize,
    /// This tick's position fix P̂_t, ENU metres.
    pub fix_enu_m: [f64; 3],
    /// The previous tick's fix P̂_{t−1}, if there was one.
    pub prev_fix_enu_m: Option<[f64; 3]>,
    /// The velocity commanded on the previous tick ū_{t−1}, ENU m/s.
    pub prev_cmd_vel_enu_m_s: Option<[f64; 3]>,
    /// Time between the two fixes, seconds.
    pub dt_s: f64,
}

/// One tick's input to a detector: the scalar the scalar detectors watch
/// (the critic's value q_t) and, when the tick has them, the receiver's
/// diagnostics for the signal-threshold detector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// The monitored scalar (q_t on the live path; any column in the CLI).
    pub value: f64,
    /// Receiver diagnostics, absent when the tick has no fix.
    pub gnss: Option<GnssDiagnostics>,
}

impl Sample {
    /// A sample carrying only a scalar.
    pub fn scalar(value: f64) -> Self {
        Self { value, gnss: None }
    }
}

/// Why a detector ignored a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SkipReason {
    /// The scalar value was NaN or infinite.
    NonFinite,
    /// The detector needs [`GnssDiagnostics`] and the sample had none (or
    /// they were not finite).
    MissingDiagnostics,
}

/// The numbers behind a verdict, per detector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Diagnostics {
    /// BOCPD after this step.
    Bocpd {
        /// Most probable run length l̂_t = argmax_l P(l_t = l | q_1:t).
        map_run_length: u64,
        /// Its posterior probability.
        map_prob: f64,
        /// Number of run-length hypotheses kept after pruning.
        support: usize,
        /// Observations consumed since the last reset.
        steps: u64,
    },
    /// Page-Hinkley after this step.
    PageHinkley {
        /// m_t − min m (the upward test statistic).
        test_increase: f64,
        /// max M − M_t (the downward test statistic).
        test_decrease: f64,
        /// Running mean of the values since the last reset.
        mean: f64,
    },
    /// The conventional GNSS checks on this fix.
    Threshold {
        /// The receiver's χ² statistic.
        chi2: f64,
        /// The χ² limit for `sats − 4` degrees of freedom at the chosen P_fa,
        /// or `None` when the fix has no redundancy (N ≤ 4).
        chi2_limit: Option<f64>,
        /// |P̂_t − (P̂_{t−1} + dt·ū_{t−1})|, metres, when the context exists.
        innovation_m: Option<f64>,
        /// The gate k·σ, metres.
        innovation_limit_m: f64,
        /// Whether the χ² test fired.
        chi2_alarm: bool,
        /// Whether the innovation gate fired.
        innovation_alarm: bool,
    },
    /// The LSTM autoencoder after this step.
    LstmAe {
        /// Reconstruction error of the window ending now (`None` until L
        /// values have been seen).
        error: Option<f64>,
        /// The fitted threshold μ_e + k·σ_e.
        threshold: f64,
    },
    /// The sample was skipped; nothing was computed.
    None,
}

/// A detector's answer for one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// Whether the detector flags a change (spoofing) at this tick.
    pub alarm: bool,
    /// Set when the sample was ignored (state unchanged).
    pub skipped: Option<SkipReason>,
    /// The detector's own numbers.
    pub diagnostics: Diagnostics,
}

impl Verdict {
    /// The verdict for an ignored sample.
    pub fn skipped(reason: SkipReason) -> Self {
        Self {
            alarm: false,
            skipped: Some(reason),
            diagnostics: Diagnostics::None,
        }
    }
}

/// The common interface of every detector.
pub trait Detector {
    /// Consume one sample and say whether it alarms.
    fn update(&mut self, sample: &Sample) -> Verdict;
    /// Forget everything seen so far (back to the freshly built state).
    fn reset(&mut self);
    /// A short stable name for logs and tables (`"bocpd"`, `"page-hinkley"`, …).
    fn name(&self) -> &'static str;
}

/// Invalid detector parameters (checked when a detector is built).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DetectError {
    /// A parameter is outside its domain; `name` is the parameter's name as
    /// the CLI spells it (without dashes).
    #[error("invalid parameter {name} = {value}: {requirement}")]
    InvalidParameter {
        name: &'static str,
        value: f64,
        requirement: &'static str,
    },
}

/// Check `value` with `ok`, or build the [`DetectError::InvalidParameter`].
pub(crate) fn check_param(
    name: &'static str,
    value: f64,
    ok: bool,
    requirement: &'static str,
) -> Result<(), DetectError> {
    if ok && !value.is_nan() {
        Ok(())
    } else {
        Err(DetectError::InvalidParameter {
            name,
            value,
            requirement,
        })
    }
}
