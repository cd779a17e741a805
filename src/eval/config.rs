//! The run's configuration ([`EvalConfig`]): everything that decides the
//! job list and the numbers. Written to `config.json` and compared on merge,
//! so shards of different runs are never combined.

use serde::{Deserialize, Serialize};

use super::calibrate;

/// What an evaluation runs (everything that decides the job list and the
/// numbers; written to `config.json`, checked on merge).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalConfig {
    /// Attacked test episodes of the main attack (and as many nominal).
    pub episodes: usize,
    /// First test seed.
    pub seed: u64,
    /// The main attack.
    pub attack: String,
    /// Nominal flights for the false-alarm rate (≥ `episodes`).
    pub nominal_flights: usize,
    /// Episodes per attack type and per drift-rate level.
    pub sweep_episodes: usize,
    /// Drift-rate levels (const-velocity speeds, m/s); `jump` is added.
    pub rates_m_s: Vec<f64>,
    /// Drift-duration levels of the paper's drift attack (T_drift, ticks).
    pub durations_steps: Vec<u32>,
    /// Label of the detector that drives the response (fallback runs).
    pub primary: String,
    /// The paper's subset size (first `paper_episodes` attacked episodes).
    pub paper_episodes: usize,
    /// The detectors (label and description), in order.
    pub detectors: Vec<(String, String)>,
    /// Scenario source name.
    pub scenario: String,
    /// Model provenance (`command` of model.json).
    pub model: String,
    /// Seed ranges (training, calibration, test bases).
    pub seed_ranges: [u64; 3],
    /// Nominal calibration flights used (seeds calibration_base + j).
    pub calibration_flights: usize,
    /// Attacked calibration flights used (same seeds, main attack).
    pub calibration_attacked: usize,
    /// The `bocpd_dq` tuning on calibration seeds.
    pub tuning: Option<calibrate::Tuning>,
    /// The `ins` check's aided-filter GNSS 1σ (horizontal, vertical), m, from the
    /// model's table (`None`: no `ins` in the run).
    #[serde(default)]
    pub ins_gnss_r_m: Option<[f64; 2]>,
}
