//! The per-episode results: [`EpisodeRecord`] (one line of
//! `episodes.jsonl`), its JSON-lines form, and the merge of `--shard K/N`
//! runs (same configuration, every job exactly once).

use serde::{Deserialize, Serialize};

use super::{EvalConfig, EvalError, Job, jobs};

/// The result of one job (one line of `episodes.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// The job.
    pub job: Job,
    /// Ticks flown.
    pub steps: usize,
    /// First attacked tick.
    pub onset_step: Option<usize>,
    /// World outcome.
    pub outcome: String,
    /// Per detector: first alarm tick.
    pub first_alarm_step: Vec<Option<usize>>,
    /// Per detector: true deviation from the twin at the first alarm, metres.
    pub deviation_at_alarm_m: Vec<Option<f64>>,
    /// Tick of the fallback switch.
    pub fallback_step: Option<usize>,
    /// Ticks skipped by the monitor.
    pub skipped_ticks: usize,
    /// True distance to the goal at the end, metres.
    pub final_goal_dist_m: f64,
    /// Growth rate of the spoofed offset |P̂ − P_true| over the first
    /// min(T_drift or 50, remaining) ticks after the onset, m/s.
    pub offset_rate_m_s: Option<f64>,
    /// q per tick (when kept; None for skipped ticks).
    pub q: Option<Vec<Option<f32>>>,
    /// What the fallback did (`mission:` jobs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fallback: Option<FallbackRecord>,
    /// The paths (figure 7's jobs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paths: Option<Paths>,
}

/// The seconds after the rollback at which the companion's error is sampled.
pub const ERROR_GROWTH_S: [f64; 4] = [10.0, 20.0, 30.0, 40.0];

/// What a `mission:` job's fallback did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FallbackRecord {
    /// The monitor's latching tick.
    pub latch_step: Option<usize>,
    /// Ticks from the latch to the estimate reaching the autopilot: the world's
    /// source switch (`ekf-source`) or its first tick aided by the companion's
    /// ExternalNav estimate (`extnav`).
    pub alarm_to_estimate_steps: Option<usize>,
    /// The change point the detectors estimated − the onset, s.
    pub change_point_minus_onset_s: Option<f64>,
    /// The state the filter returned to − the onset, s (negative: before it).
    pub reached_minus_onset_s: Option<f64>,
    /// The rollback was limited by the buffer.
    pub limited: bool,
    /// Tick of the escalation on the companion's uncertainty.
    pub escalation_step: Option<usize>,
    /// GNSS updates the companion filter applied after the rollback.
    pub gnss_applied_after_rollback: u64,
    /// The companion's horizontal error |estimate − truth| at
    /// [`ERROR_GROWTH_S`] after the rollback, m (None past the episode's end).
    pub err_h_m: Vec<Option<f64>>,
    /// Its horizontal 1σ at the same times, m.
    pub sigma_h_m: Vec<Option<f64>>,
    /// The companion's horizontal error at the last tick, m.
    pub final_err_h_m: Option<f64>,
}

/// Horizontal paths (east, north), m, per tick: truth, the spoofed fix, and the
/// position the tick navigated on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Paths {
    /// True path.
    pub truth: Vec<[f32; 2]>,
    /// The GNSS fix.
    pub spoofed: Vec<[f32; 2]>,
    /// What the tick navigated on (NaN = skipped).
    pub nav: Vec<[f32; 2]>,
}

/// Serialise records as JSON lines.
///
/// # Errors
/// Serialisation errors (none for these types).
pub fn records_to_jsonl(records: &[EpisodeRecord]) -> Result<String, serde_json::Error> {
    let mut s = String::new();
    for r in records {
        s.push_str(&serde_json::to_string(r)?);
        s.push('\n');
    }
    Ok(s)
}

/// Parse JSON lines; `what` names the file in errors.
///
/// # Errors
/// A line that does not parse (named by its number).
pub fn records_from_jsonl(text: &str, what: &str) -> Result<Vec<EpisodeRecord>, EvalError> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| EvalError::Invalid {
                flag: "merge",
                reason: format!("{what}: line {}: {e}", i + 1),
            })
        })
        .collect()
}

/// Combine shard records: same configuration, no duplicate or missing job.
///
/// # Errors
/// Mismatched configurations, duplicates or gaps.
pub fn merge(
    parts: Vec<(EvalConfig, Vec<EpisodeRecord>)>,
) -> Result<(EvalConfig, Vec<EpisodeRecord>), EvalError> {
    let mut it = parts.into_iter();
    let Some((cfg, mut all)) = it.next() else {
        return Err(EvalError::Invalid {
            flag: "merge",
            reason: "no shard directories given".into(),
        });
    };
    for (c, r) in it {
        if c != cfg {
            return Err(EvalError::Invalid {
                flag: "merge",
                reason: "shards were run with different configurations (config.json differs)"
                    .into(),
            });
        }
        all.extend(r);
    }
    all.sort_by_key(|r| r.job.index);
    let expected = jobs(&cfg)?;
    if all.len() != expected.len() {
        return Err(EvalError::Invalid {
            flag: "merge",
            reason: format!(
                "{} episodes found, the configuration has {} (missing or duplicate shards)",
                all.len(),
                expected.len()
            ),
        });
    }
    for (r, j) in all.iter().zip(&expected) {
        if &r.job != j {
            return Err(EvalError::Invalid {
                flag: "merge",
                reason: format!("job {} is missing or duplicated", j.index),
            });
        }
    }
    Ok((cfg, all))
}
