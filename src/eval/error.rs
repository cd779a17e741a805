//! The evaluation's errors: one typed error for the library side of
//! `driftguard eval` (the command line turns it into a one-line report).

use super::episode;

/// Errors of the evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// An episode failed.
    #[error("episode {index} (seed {seed}): {source}")]
    Episode {
        /// Job index.
        index: usize,
        /// World seed.
        seed: u64,
        /// Why.
        source: episode::EpisodeError,
    },
    /// A detector could not be built.
    #[error("detector: {0}")]
    Detector(#[from] crate::detect::DetectError),
    /// Seeds outside the test range.
    #[error(
        "--seed {seed}: test seeds must start at or above the model's test range base {test_base} (training and calibration seeds are never evaluated)"
    )]
    SeedNotInTestRange {
        /// Given seed.
        seed: u64,
        /// The model's test base.
        test_base: u64,
    },
    /// An invalid option value.
    #[error("{flag}: {reason}")]
    Invalid {
        /// The flag.
        flag: &'static str,
        /// Why.
        reason: String,
    },
    /// The primary detector label is not configured.
    #[error("--primary {primary}: no such detector (have: {})", .have.join(", "))]
    UnknownPrimary {
        /// The label asked for.
        primary: String,
        /// The labels configured, in order.
        have: Vec<String>,
    },
    /// The model has no nominal critic statistics μ0, σ0.
    #[error("model.json: no calibration (μ0, σ0) — retrain with calibration episodes")]
    NoCalibration,
    /// A calibration flight failed (reported as the episode's own error).
    #[error(transparent)]
    CalibrationFlight(episode::EpisodeError),
    /// The detectors of the calibration flights could not be built
    /// (reported as the detector's own error).
    #[error(transparent)]
    CalibrationDetector(crate::detect::DetectError),
    /// The model could not be loaded.
    #[error("model: {0}")]
    Model(#[from] crate::agent::model::ModelError),
    /// The monitor's detector set lacks its primary.
    #[error("detectors: {0}")]
    Factory(#[from] crate::monitor::FactoryError),
    /// The calibration flights could not train the LSTM autoencoder.
    #[error("lstm_ae training: {0}")]
    Lstm(#[from] crate::detect::lstm_ae::LstmAeError),
}
