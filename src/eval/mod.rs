//! The evaluation behind `driftguard eval` (the README's "Results: the
//! paper's experiment, and beyond it"): the paper's Figures 2–5 and its
//! detection table, then the experiments it lacks — in-process, with the
//! same tick the daemon runs ([`episode::run_episode`]).
//!
//! ## Protocol
//! Three disjoint seed ranges from the model's `seeds` (model.json):
//! training (the agent; never used here), calibration (nominal flights that
//! fit the LSTM autoencoder and measure the innovation statistics of the
//! beyond-the-paper detector; the model's own μ0, σ0 of q come from the same
//! range) and test (every reported number). The test seeds are
//! `seed + j` with `seed ≥ test_base`; nothing is chosen on them.
//!
//! ## Metrics (per detector)
//! - Per-step labels: y_t = 1 from the attack's onset tick on in attacked
//!   episodes, never in nominal ones.
//! - Alarms latch: ŷ_t = 1 from the detector's first alarm on.
//! - Per episode: accuracy = mean(ŷ_t = y_t), FNR = FN/(TP + FN) over the
//!   attacked ticks, FPR = FP/(FP + TN) over the clean ticks; then mean and
//!   (population) standard deviation over the attacked test episodes (the
//!   paper's protocol); nominal flights are reported separately.
//! - Delay = first alarm − onset (ticks) over detected episodes; an alarm
//!   before the onset is a false alarm (the episode then counts as not
//!   detected: the latch already fired).
//! - Deviation at detection: |P_true(t_alarm) − P_true,twin(t_alarm)|, the
//!   twin being the same seed flown without the attack (the intended
//!   track; identical up to the onset because every consumer has its own
//!   random stream).
//! - False alarms per flight hour: nominal flights with an alarm / hours
//!   simulated (a latched alarm ends a flight's count at one).
//! - Mission outcome: the attacked test seeds flown again with the
//!   `ekf-source` response on the primary detector's first alarm.
//!
//! Determinism: the job list is a pure function of the configuration;
//! episodes run on `threads` workers and results are stored by job index,
//! then serialised (`episodes.jsonl`) and the metrics are computed from the
//! parsed records, so a run, any thread count and any `--shard K/N` set
//! merged with [`merge()`] give byte-identical `metrics.json`.
//!
//! ## Modules
//! - [`config`]: [`EvalConfig`], what a run runs (`config.json`);
//! - [`mod@jobs`]: the deterministic job grid;
//! - [`pipeline`]: the calibration flights, the LSTM autoencoder and the
//!   detectors they calibrate, the configuration of a run;
//! - [`runner`]: jobs flown on worker threads into [`EpisodeRecord`]s;
//! - [`records`]: `episodes.jsonl` and the merge of shards;
//! - [`stats`], [`mod@metrics`]: `metrics.json`;
//! - [`report`], [`figures`]: `metrics.md`, the summary table and the figures;
//! - [`calibrate`]: the one grid search on calibration seeds (`bocpd_dq`, and `ins` with
//!   its aided filter's GNSS R for `driftguard calibrate`);
//! - the compared detectors are [`crate::monitor::DetectorSpec`]s, built by the
//!   monitor's one factory;
//! - [`episode`]: one in-process episode, and [`episode::ShippedSetup`], the shipped
//!   model with its default monitor for tests that fly it;
//! - [`error`]: the typed [`EvalError`].

pub mod calibrate;
pub mod config;
pub mod episode;
pub mod error;
pub mod figures;
pub mod flight_plot;
pub mod jobs;
pub mod metrics;
pub mod observe;
pub mod pipeline;
pub mod profile_fit;
pub mod reallogs;
pub mod records;
pub mod report;
pub mod runner;
pub mod stats;

pub use config::EvalConfig;
pub use error::EvalError;
pub use jobs::{ATTACK_LIBRARY, Job, jobs, rate_levels};
pub use metrics::{
    DetectionMetrics, Metrics, MissionSection, NominalMetrics, NominalSection, OutcomeRates,
    metrics,
};
pub use records::{EpisodeRecord, merge, records_from_jsonl, records_to_jsonl};
pub use runner::{EvalContext, run_jobs};
pub use stats::{MeanStd, MedianP95};
