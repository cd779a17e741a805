//! The metrics (`metrics.json`): per-episode confusion rates with latched
//! alarms, detection delay and deviation at the alarm, false alarms per
//! flight hour, mission outcomes with and without the fallback; computed
//! from parsed records only, so a run and merged shards agree byte for byte.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::stats::{MeanStd, MedianP95, mean_std, median_p95};
use super::{ATTACK_LIBRARY, EpisodeRecord, EvalConfig, rate_levels};

/// Per-episode confusion rates of one detector.
fn episode_rates(r: &EpisodeRecord, det: usize) -> (f64, Option<f64>, Option<f64>) {
    let onset = if r.job.attack.is_some() {
        r.onset_step
    } else {
        None
    };
    let alarm = r.first_alarm_step.get(det).copied().flatten();
    let (mut tp, mut fp, mut tn, mut fn_) = (0usize, 0usize, 0usize, 0usize);
    for t in 0..r.steps {
        let y = onset.is_some_and(|o| t >= o);
        let yh = alarm.is_some_and(|a| t >= a);
        match (y, yh) {
            (true, true) => tp += 1,
            (true, false) => fn_ += 1,
            (false, true) => fp += 1,
            (false, false) => tn += 1,
        }
    }
    let n = r.steps.max(1) as f64;
    let acc = (tp + tn) as f64 / n;
    let fnr = (tp + fn_ > 0).then(|| fn_ as f64 / (tp + fn_) as f64);
    let fpr = (fp + tn > 0).then(|| fp as f64 / (fp + tn) as f64);
    (acc, fnr, fpr)
}

/// Detection metrics of one detector over a set of attacked episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionMetrics {
    /// Episodes in the set.
    pub episodes: usize,
    /// Per-episode accuracy.
    pub accuracy: MeanStd,
    /// Per-episode FNR (episodes with attacked ticks).
    pub fnr: MeanStd,
    /// Per-episode FPR (episodes with clean ticks).
    pub fpr: MeanStd,
    /// Delay (ticks) over detected episodes.
    pub delay_steps: MedianP95,
    /// Delay in seconds.
    pub delay_s: MedianP95,
    /// Fraction of episodes with the first alarm at or after the onset.
    pub detected_fraction: f64,
    /// Episodes whose first alarm came before the onset.
    pub false_alarm_episodes: usize,
    /// True deviation from the twin at the first alarm (detected episodes), metres.
    pub deviation_at_alarm_m: MedianP95,
    /// Episodes where the attack never started before the flight ended.
    pub no_onset_episodes: usize,
}

fn detection(records: &[&EpisodeRecord], det: usize, dt_s: f64) -> DetectionMetrics {
    let (mut acc, mut fnr, mut fpr, mut delay, mut dev) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut detected, mut false_alarm, mut no_onset) = (0usize, 0usize, 0usize);
    for r in records {
        let (a, n, p) = episode_rates(r, det);
        acc.push(a);
        fnr.extend(n);
        fpr.extend(p);
        let alarm = r.first_alarm_step.get(det).copied().flatten();
        match (r.onset_step, alarm) {
            (None, Some(_)) => {
                false_alarm += 1;
                no_onset += 1;
            }
            (None, None) => no_onset += 1,
            (Some(o), Some(a)) if a < o => false_alarm += 1,
            (Some(o), Some(a)) => {
                detected += 1;
                delay.push((a - o) as f64);
                if let Some(d) = r.deviation_at_alarm_m.get(det).copied().flatten() {
                    dev.push(d);
                }
            }
            (Some(_), None) => {}
        }
    }
    let delay_s: Vec<f64> = delay.iter().map(|d| d * dt_s).collect();
    DetectionMetrics {
        episodes: records.len(),
        accuracy: mean_std(&acc),
        fnr: mean_std(&fnr),
        fpr: mean_std(&fpr),
        delay_steps: median_p95(&delay),
        delay_s: median_p95(&delay_s),
        detected_fraction: detected as f64 / records.len().max(1) as f64,
        false_alarm_episodes: false_alarm,
        deviation_at_alarm_m: median_p95(&dev),
        no_onset_episodes: no_onset,
    }
}

/// Nominal-flight metrics of one detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NominalMetrics {
    /// Flights with an alarm.
    pub false_alarm_flights: usize,
    /// False alarms per flight hour.
    pub false_alarms_per_hour: f64,
    /// Per-flight FPR.
    pub fpr: MeanStd,
}

/// Outcome rates of a set of flights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutcomeRates {
    /// Flights.
    pub flights: usize,
    /// Reached the goal.
    pub goal: f64,
    /// Hit the obstacle.
    pub collision: f64,
    /// Neither (left the arena or timed out).
    pub diverted: f64,
}

fn outcomes(records: &[&EpisodeRecord]) -> OutcomeRates {
    let n = records.len().max(1) as f64;
    let c = |o: &str| records.iter().filter(|r| r.outcome == o).count() as f64 / n;
    let goal = c("goal");
    let collision = c("collision");
    OutcomeRates {
        flights: records.len(),
        goal,
        collision,
        diverted: if records.is_empty() {
            0.0
        } else {
            1.0 - goal - collision
        },
    }
}

/// The nominal section of metrics.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NominalSection {
    /// Flights.
    pub flights: usize,
    /// Hours simulated.
    pub flight_hours: f64,
    /// Per detector.
    pub detectors: BTreeMap<String, NominalMetrics>,
    /// Outcomes (no attack, no fallback).
    pub outcomes: OutcomeRates,
}

/// The first step of the monitor's default response chain
/// ([`crate::config::DEFAULT_RESPONSE`]): the mission headline's response.
pub const DEFAULT_RESPONSE_STEP: &str = "extnav";

/// The mission-outcome section: the attacked test seeds without a fallback and
/// with the monitor's default response (the headline), then `ekf-source` on the
/// same seeds with its drift-duration sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MissionSection {
    /// The detector driving the fallback.
    pub primary: String,
    /// The response the monitor takes by default: the first step of its default
    /// chain ([`crate::config::DEFAULT_RESPONSE`]), `extnav`.
    pub response: String,
    /// Attacked flights, alarm only.
    pub without_fallback: OutcomeRates,
    /// The same seeds with the default response on the primary's latch (the
    /// paper's-drift `extnav` row of [`FallbackComparison`]); `None` when the run
    /// flies no mission comparison.
    pub with_response: Option<OutcomeRates>,
    /// The same seeds, `ekf-source` on the primary's first alarm: navigate on the
    /// autopilot's dead-reckoned estimate.
    pub with_ekf_source: OutcomeRates,
    /// `ekf-source` flights in which the switch happened.
    pub ekf_source_engaged: usize,
    /// `ekf-source` switch tick − onset (ticks), over engaged flights.
    pub ekf_source_delay_steps: MedianP95,
    /// Per drift duration T_drift: (without the fallback, with `ekf-source`).
    pub by_duration: BTreeMap<String, (OutcomeRates, OutcomeRates)>,
    /// True distance to the goal at the end without the fallback, metres.
    pub final_goal_dist_without_m: MedianP95,
    /// The same with `ekf-source`.
    pub final_goal_dist_ekf_source_m: MedianP95,
}

/// One fallback at one attack level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FallbackOutcome {
    /// Outcomes.
    pub outcomes: OutcomeRates,
    /// Final true distance to the goal, m.
    pub final_goal_dist_m: MedianP95,
    /// Flights in which the fallback engaged (the monitor latched and acted).
    pub engaged: usize,
    /// Latch → the estimate reaching the autopilot, s (engaged flights).
    pub alarm_to_estimate_s: MedianP95,
    /// Flights escalated on the companion's uncertainty.
    pub escalated: usize,
    /// Rollbacks limited by the buffer.
    pub limited: usize,
    /// The detectors' change point − the onset, s.
    pub change_point_minus_onset_s: MedianP95,
    /// GNSS updates the companion applied after a rollback, summed (0 expected).
    pub gnss_applied_after_rollback: u64,
}

/// The companion's unaided horizontal error some time after the rollback.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorGrowth {
    /// Seconds after the rollback.
    pub after_s: f64,
    /// Flights still flying then.
    pub flights: usize,
    /// |estimate − truth| horizontal, m.
    pub err_h_m: MedianP95,
    /// The filter's own horizontal 1σ, m.
    pub sigma_h_m: MedianP95,
}

/// The mission comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FallbackComparison {
    /// The detector whose latch starts every fallback.
    pub primary: String,
    /// Attack levels in report order.
    pub levels: Vec<String>,
    /// Level → fallback (`none`, `ekf-source`, `extnav`) → outcome.
    pub by_level: BTreeMap<String, BTreeMap<String, FallbackOutcome>>,
    /// Nominal flights on which the primary alarmed (the fallback would engage).
    pub nominal_engaged: usize,
    /// Nominal flights.
    pub nominal_flights: usize,
    /// The `extnav` companion's error growth on the paper's drift (engaged flights).
    pub error_growth: Vec<ErrorGrowth>,
}

fn fallback_outcome(set: &[&EpisodeRecord], primary: Option<usize>, dt_s: f64) -> FallbackOutcome {
    let fb: Vec<&super::records::FallbackRecord> =
        set.iter().filter_map(|r| r.fallback.as_ref()).collect();
    let engaged = match primary {
        // The alarm-only group: engaged = the primary latched.
        Some(i) => set
            .iter()
            .filter(|r| r.first_alarm_step.get(i).copied().flatten().is_some())
            .count(),
        None => fb.iter().filter(|f| f.latch_step.is_some()).count(),
    };
    let d: Vec<f64> = set
        .iter()
        .map(|r| r.final_goal_dist_m)
        .filter(|x| x.is_finite())
        .collect();
    let a2e: Vec<f64> = fb
        .iter()
        .filter_map(|f| f.alarm_to_estimate_steps)
        .map(|s| s as f64 * dt_s)
        .collect();
    let cp: Vec<f64> = fb
        .iter()
        .filter_map(|f| f.change_point_minus_onset_s)
        .collect();
    FallbackOutcome {
        outcomes: outcomes(set),
        final_goal_dist_m: median_p95(&d),
        engaged,
        alarm_to_estimate_s: median_p95(&a2e),
        escalated: fb.iter().filter(|f| f.escalation_step.is_some()).count(),
        limited: fb.iter().filter(|f| f.limited).count(),
        change_point_minus_onset_s: median_p95(&cp),
        gnss_applied_after_rollback: fb.iter().map(|f| f.gnss_applied_after_rollback).sum(),
    }
}

fn fallback_comparison(
    cfg: &EvalConfig,
    records: &[EpisodeRecord],
    dt_s: f64,
) -> Option<FallbackComparison> {
    let group =
        |g: &str| -> Vec<&EpisodeRecord> { records.iter().filter(|r| r.job.group == g).collect() };
    let primary = super::jobs::mission_primary(cfg);
    let pi = cfg.detectors.iter().position(|(l, _)| *l == primary);
    let levels: Vec<String> = super::jobs::mission_levels(cfg)
        .into_iter()
        .map(|l| l.0)
        .collect();
    if !records.iter().any(|r| r.job.group.starts_with("mission:")) {
        return None;
    }
    let mut by_level = BTreeMap::new();
    for level in &levels {
        let mut m = BTreeMap::new();
        m.insert(
            "none".to_string(),
            fallback_outcome(
                &group(&super::jobs::mission_none_group(cfg, level)),
                pi,
                dt_s,
            ),
        );
        for fb in super::jobs::MISSION_FALLBACKS {
            m.insert(
                fb.to_string(),
                fallback_outcome(&group(&format!("mission:{fb}:{level}")), None, dt_s),
            );
        }
        by_level.insert(level.clone(), m);
    }
    let extnav: Vec<&super::records::FallbackRecord> = records
        .iter()
        // The paper's drift only: there the change point is right (≈ the onset), so
        // the error is the inertial growth alone, not a late rollback's.
        .filter(|r| r.job.group == "mission:extnav:drift")
        .filter_map(|r| r.fallback.as_ref())
        .collect();
    let error_growth = super::records::ERROR_GROWTH_S
        .iter()
        .enumerate()
        .map(|(k, &after_s)| {
            let e: Vec<f64> = extnav
                .iter()
                .filter_map(|f| f.err_h_m.get(k).copied().flatten())
                .collect();
            let sg: Vec<f64> = extnav
                .iter()
                .filter_map(|f| f.sigma_h_m.get(k).copied().flatten())
                .collect();
            ErrorGrowth {
                after_s,
                flights: e.len(),
                err_h_m: median_p95(&e),
                sigma_h_m: median_p95(&sg),
            }
        })
        .collect();
    let nominal = group("nominal");
    Some(FallbackComparison {
        primary,
        levels,
        by_level,
        nominal_engaged: pi.map_or(0, |i| {
            nominal
                .iter()
                .filter(|r| r.first_alarm_step.get(i).copied().flatten().is_some())
                .count()
        }),
        nominal_flights: nominal.len(),
        error_growth,
    })
}

/// metrics.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Attacked test episodes.
    pub episodes: usize,
    /// First test seed.
    pub seed: u64,
    /// Main attack.
    pub attack: String,
    /// Main table: per detector over the attacked episodes.
    pub detectors: BTreeMap<String, DetectionMetrics>,
    /// The paper's scale: the first `paper_episodes` attacked episodes.
    pub paper: BTreeMap<String, DetectionMetrics>,
    /// Nominal flights.
    pub nominal: NominalSection,
    /// Every attack type of the world.
    pub attacks: BTreeMap<String, BTreeMap<String, DetectionMetrics>>,
    /// Drift-rate sweep (jump, const-velocity speeds, ramp accelerations).
    pub drift_rate: BTreeMap<String, BTreeMap<String, DetectionMetrics>>,
    /// The paper's drift at other durations T_drift (ticks).
    pub drift_duration: BTreeMap<String, BTreeMap<String, DetectionMetrics>>,
    /// Measured spoofed-offset growth rate per sweep group (median, m/s).
    pub offset_rate_m_s: BTreeMap<String, MedianP95>,
    /// With vs without the fallback.
    pub mission: MissionSection,
    /// Issue 14: none / `ekf-source` / `extnav` on the same seeds, by attack level.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fallbacks: Option<FallbackComparison>,
    /// Configuration.
    pub config: EvalConfig,
}

/// Compute the metrics from parsed records (sorted by job index).
pub fn metrics(cfg: &EvalConfig, records: &[EpisodeRecord], dt_s: f64) -> Metrics {
    let group =
        |g: &str| -> Vec<&EpisodeRecord> { records.iter().filter(|r| r.job.group == g).collect() };
    let labels: Vec<&str> = cfg.detectors.iter().map(|(l, _)| l.as_str()).collect();
    let table = |set: &[&EpisodeRecord]| -> BTreeMap<String, DetectionMetrics> {
        labels
            .iter()
            .enumerate()
            .map(|(i, l)| (l.to_string(), detection(set, i, dt_s)))
            .collect()
    };
    let attacked = group("attacked");
    let paper: Vec<&EpisodeRecord> = attacked.iter().copied().take(cfg.paper_episodes).collect();
    let nominal = group("nominal");
    let ticks: usize = nominal.iter().map(|r| r.steps).sum();
    let hours = ticks as f64 * dt_s / 3600.0;
    let nominal_dets = labels
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let flights = nominal
                .iter()
                .filter(|r| r.first_alarm_step.get(i).copied().flatten().is_some())
                .count();
            let fpr: Vec<f64> = nominal
                .iter()
                .filter_map(|r| episode_rates(r, i).2)
                .collect();
            (
                l.to_string(),
                NominalMetrics {
                    false_alarm_flights: flights,
                    false_alarms_per_hour: if hours > 0.0 {
                        flights as f64 / hours
                    } else {
                        0.0
                    },
                    fpr: mean_std(&fpr),
                },
            )
        })
        .collect();
    let attacks = ATTACK_LIBRARY
        .iter()
        .map(|a| {
            (
                a.name().to_string(),
                table(&group(&format!("attack:{}", a.name()))),
            )
        })
        .collect();
    let drift_rate = rate_levels(cfg)
        .into_iter()
        .map(|l| {
            let t = table(&group(&format!("rate:{l}")));
            (l, t)
        })
        .collect();
    let drift_duration = cfg
        .durations_steps
        .iter()
        .map(|d| (d.to_string(), table(&group(&format!("duration:{d}")))))
        .collect();
    let mut offset_rate_m_s = BTreeMap::new();
    // The mission comparison's groups have their own section.
    let mut groups: Vec<&str> = records
        .iter()
        .map(|r| r.job.group.as_str())
        .filter(|g| !g.starts_with("mission:"))
        .collect();
    groups.dedup();
    for g in groups {
        let rates: Vec<f64> = group(g).iter().filter_map(|r| r.offset_rate_m_s).collect();
        if !rates.is_empty() {
            offset_rate_m_s.insert(g.to_string(), median_p95(&rates));
        }
    }
    let final_dist = |set: &[&EpisodeRecord]| {
        let d: Vec<f64> = set
            .iter()
            .map(|r| r.final_goal_dist_m)
            .filter(|x| x.is_finite())
            .collect();
        median_p95(&d)
    };
    let fallback = group("fallback");
    let engaged: Vec<f64> = fallback
        .iter()
        .filter_map(|r| match (r.fallback_step, r.onset_step) {
            (Some(f), Some(o)) => Some(f as f64 - o as f64),
            _ => None,
        })
        .collect();
    let fallbacks = fallback_comparison(cfg, records, dt_s);
    Metrics {
        episodes: cfg.episodes,
        seed: cfg.seed,
        attack: cfg.attack.clone(),
        detectors: table(&attacked),
        paper: table(&paper),
        nominal: NominalSection {
            flights: nominal.len(),
            flight_hours: hours,
            detectors: nominal_dets,
            outcomes: outcomes(&nominal),
        },
        attacks,
        drift_rate,
        drift_duration,
        offset_rate_m_s,
        mission: MissionSection {
            by_duration: cfg
                .durations_steps
                .iter()
                .map(|d| {
                    (
                        d.to_string(),
                        (
                            outcomes(&group(&format!("duration:{d}"))),
                            outcomes(&group(&format!("fallback_duration:{d}"))),
                        ),
                    )
                })
                .collect(),
            final_goal_dist_without_m: final_dist(&attacked),
            final_goal_dist_ekf_source_m: final_dist(&fallback),
            primary: cfg.primary.clone(),
            response: DEFAULT_RESPONSE_STEP.to_owned(),
            without_fallback: outcomes(&attacked),
            with_response: fallbacks.as_ref().and_then(|fc| {
                fc.by_level
                    .get("drift")
                    .and_then(|by| by.get(DEFAULT_RESPONSE_STEP))
                    .map(|o| o.outcomes.clone())
            }),
            with_ekf_source: outcomes(&fallback),
            ekf_source_engaged: fallback
                .iter()
                .filter(|r| r.fallback_step.is_some())
                .count(),
            ekf_source_delay_steps: median_p95(&engaged),
        },
        fallbacks,
        config: cfg.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::DEFAULT_RESPONSE_STEP;

    #[test]
    fn the_mission_headline_names_the_first_step_of_the_default_chain() {
        let first = crate::config::DEFAULT_RESPONSE.split(',').next();
        assert_eq!(first, Some(DEFAULT_RESPONSE_STEP));
        assert!(super::super::jobs::MISSION_FALLBACKS.contains(&DEFAULT_RESPONSE_STEP));
    }
}
