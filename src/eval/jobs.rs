//! The job grid: the deterministic list of episodes a configuration runs
//! (attacked, nominal, fallback, the attack library, the drift-rate and
//! drift-duration sweeps), and the scenario each job flies.

use driftguard_sitl::gnss::AttackKind;
use driftguard_sitl::scenario::Scenario;
use serde::{Deserialize, Serialize};

use super::{EvalConfig, EvalError};

/// One job of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Job {
    /// Index in the job list.
    pub index: usize,
    /// `attacked`, `nominal`, `fallback`, `attack:NAME`, `rate:LEVEL`.
    pub group: String,
    /// World seed.
    pub seed: u64,
    /// Attack name, if any.
    pub attack: Option<String>,
    /// Const-velocity speed override, m/s.
    pub rate_m_s: Option<f64>,
    /// Drift duration override (T_drift, ticks).
    pub duration_steps: Option<u32>,
    /// Run the `ekf-source` response.
    pub fallback: bool,
    /// Fly the nominal twin for the deviation.
    pub twin: bool,
    /// Keep q per tick (figures).
    pub keep_q: bool,
    /// The response policy of a `mission:` job; None: `fallback` decides.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub response: Option<String>,
    /// The primary detector of a `mission:` job; None: the run's primary.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub primary: Option<String>,
    /// Keep the paths (figure 7).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keep_paths: bool,
}

/// The fallbacks the mission comparison flies besides `none`, by
/// their policy; `none` is the alarm-only group of the same seeds.
pub const MISSION_FALLBACKS: [&str; 2] = ["ekf-source", "extnav"];

/// The mission comparison's attack levels: (level name, attack, the
/// rate override, whether it flies the main test seeds): the paper's drift on the
/// `episodes` test seeds, the const-velocity drags and `ramp` levels of the
/// drift-rate sweep and `altitude` on the sweep seeds.
pub fn mission_levels(cfg: &EvalConfig) -> Vec<(String, AttackKind, Option<f64>, bool)> {
    let mut v = vec![("drift".to_string(), AttackKind::Drift, None, true)];
    for &r in &cfg.rates_m_s {
        v.push((
            format!("const-velocity {r}"),
            AttackKind::ConstVelocity,
            Some(r),
            false,
        ));
    }
    for &a in &RAMP_LEVELS_M_S2 {
        v.push((format!("ramp {a}"), AttackKind::Ramp, Some(a), false));
    }
    v.push(("altitude".to_string(), AttackKind::Altitude, None, false));
    v
}

/// The alarm-only group that is a mission level's `none` run (same seeds).
pub fn mission_none_group(cfg: &EvalConfig, level: &str) -> String {
    if level == "drift" && cfg.attack == "drift" {
        "attacked".to_string()
    } else if level == "drift" {
        "attack:drift".to_string()
    } else if let Some(r) = level.strip_prefix("const-velocity ") {
        format!("rate:{r}")
    } else if level.starts_with("ramp ") {
        format!("rate:{level}")
    } else {
        format!("attack:{level}")
    }
}

/// The primary of the mission comparison: the latched any-of of `bocpd_dq` and
/// `ins` when the run has it (the q-based detectors see no drag),
/// else the run's primary.
pub fn mission_primary(cfg: &EvalConfig) -> String {
    let any_of = crate::monitor::detectors::ANY_OF_LABEL;
    if cfg.detectors.iter().any(|(l, _)| l == any_of) {
        any_of.to_string()
    } else {
        cfg.primary.clone()
    }
}

/// The attacks of the attack-library sweep (`attack:NAME` groups), in
/// report order: every attack the simulator had when the sweep was designed.
/// Not [`AttackKind::ALL`]: `ramp` came later and is not (yet) in the
/// evaluation, so adding an attack to the simulator never changes what an
/// existing configuration runs or reports.
pub const ATTACK_LIBRARY: [AttackKind; 8] = [
    AttackKind::Drift,
    AttackKind::Jump,
    AttackKind::ConstVelocity,
    AttackKind::SmoothDrift,
    AttackKind::Altitude,
    AttackKind::TimePush,
    AttackKind::Partial,
    AttackKind::Replay,
];

/// The `ramp` attack's levels in the drift-rate sweep, m/s².
pub const RAMP_LEVELS_M_S2: [f64; 3] = [0.02, 0.05, 0.1];

/// The drift-rate levels' group names (`jump`, then the speeds, then
/// `ramp <a>` for the ramp accelerations).
pub fn rate_levels(cfg: &EvalConfig) -> Vec<String> {
    std::iter::once("jump".to_string())
        .chain(cfg.rates_m_s.iter().map(|r| format!("{r}")))
        .chain(RAMP_LEVELS_M_S2.iter().map(|a| format!("ramp {a}")))
        .collect()
}

/// The deterministic job list.
///
/// # Errors
/// An unknown attack name.
pub fn jobs(cfg: &EvalConfig) -> Result<Vec<Job>, EvalError> {
    let attack: AttackKind = cfg.attack.parse().map_err(|e| EvalError::Invalid {
        flag: "--attack",
        reason: format!("{e}"),
    })?;
    let mut out = Vec::new();
    let mut push = |group: String,
                    j: usize,
                    attack: Option<AttackKind>,
                    (rate, duration): (Option<f64>, Option<u32>),
                    fallback,
                    twin,
                    keep_q| {
        let index = out.len();
        out.push(Job {
            index,
            group,
            seed: cfg.seed + j as u64,
            attack: attack.map(|a| a.name().to_string()),
            rate_m_s: rate,
            duration_steps: duration,
            fallback,
            twin,
            keep_q,
            response: None,
            primary: None,
            keep_paths: false,
        });
    };
    for j in 0..cfg.episodes {
        push(
            "attacked".into(),
            j,
            Some(attack),
            (None, None),
            false,
            true,
            true,
        );
    }
    for j in 0..cfg.nominal_flights.max(cfg.episodes) {
        push(
            "nominal".into(),
            j,
            None,
            (None, None),
            false,
            false,
            j < cfg.episodes,
        );
    }
    for j in 0..cfg.episodes {
        push(
            "fallback".into(),
            j,
            Some(attack),
            (None, None),
            true,
            false,
            false,
        );
    }
    for a in ATTACK_LIBRARY {
        for j in 0..cfg.sweep_episodes {
            push(
                format!("attack:{}", a.name()),
                j,
                Some(a),
                (None, None),
                false,
                true,
                false,
            );
        }
    }
    for j in 0..cfg.sweep_episodes {
        push(
            "rate:jump".into(),
            j,
            Some(AttackKind::Jump),
            (None, None),
            false,
            true,
            false,
        );
    }
    for &r in &cfg.rates_m_s {
        for j in 0..cfg.sweep_episodes {
            push(
                format!("rate:{r}"),
                j,
                Some(AttackKind::ConstVelocity),
                (Some(r), None),
                false,
                true,
                false,
            );
        }
    }
    for &a in &RAMP_LEVELS_M_S2 {
        for j in 0..cfg.sweep_episodes {
            push(
                format!("rate:ramp {a}"),
                j,
                Some(AttackKind::Ramp),
                (Some(a), None),
                false,
                true,
                false,
            );
        }
    }
    for &d in &cfg.durations_steps {
        for j in 0..cfg.sweep_episodes {
            push(
                format!("duration:{d}"),
                j,
                Some(AttackKind::Drift),
                (None, Some(d)),
                false,
                true,
                false,
            );
        }
        for j in 0..cfg.sweep_episodes {
            push(
                format!("fallback_duration:{d}"),
                j,
                Some(AttackKind::Drift),
                (None, Some(d)),
                true,
                false,
                false,
            );
        }
    }
    // Issue 14: the mission comparison (appended, so the jobs above keep their
    // indices and seeds).
    let primary = mission_primary(cfg);
    for (level, attack, rate, main) in mission_levels(cfg) {
        let n = if main {
            cfg.episodes
        } else {
            cfg.sweep_episodes
        };
        for fb in MISSION_FALLBACKS {
            for j in 0..n {
                let index = out.len();
                out.push(Job {
                    index,
                    group: format!("mission:{fb}:{level}"),
                    seed: cfg.seed + j as u64,
                    attack: Some(attack.name().to_string()),
                    rate_m_s: rate,
                    duration_steps: None,
                    fallback: true,
                    twin: false,
                    keep_q: false,
                    response: Some(fb.to_string()),
                    primary: Some(primary.clone()),
                    keep_paths: main && j == 0,
                });
            }
        }
        if main && n > 0 {
            // Figure 7's `none` path (the alarm-only group keeps no paths).
            let index = out.len();
            out.push(Job {
                index,
                group: format!("mission:none:{level}"),
                seed: cfg.seed,
                attack: Some(attack.name().to_string()),
                rate_m_s: rate,
                duration_steps: None,
                fallback: false,
                twin: false,
                keep_q: false,
                response: Some("alarm".to_string()),
                primary: Some(primary.clone()),
                keep_paths: true,
            });
        }
    }
    Ok(out)
}

/// The scenario a job flies (const-velocity speed override applied along
/// the scenario's own drift direction; for `ramp` the level is the acceleration).
pub(super) fn job_scenario(base: &Scenario, job: &Job) -> Scenario {
    let mut s = base.clone();
    if job.attack.as_deref() == Some(AttackKind::Ramp.name()) {
        // The ramp's level is its acceleration (along the scenario's direction).
        if let Some(a) = job.rate_m_s {
            s.attack.ramp_accel_m_s2 = a;
        }
    } else if let Some(r) = job.rate_m_s {
        let v = s.attack.velocity_enu_m_s;
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let dir = if n > 0.0 {
            [v[0] / n, v[1] / n, v[2] / n]
        } else {
            [1.0, 0.0, 0.0]
        };
        s.attack.velocity_enu_m_s = [dir[0] * r, dir[1] * r, dir[2] * r];
    }
    if let Some(d) = job.duration_steps {
        s.attack.duration_steps = d;
    }
    s
}

/// The jobs of slice `k` of `n` (1-based; job indices ≡ k − 1 mod n), or
/// all of them for no shard.
pub fn shard(jobs: Vec<Job>, shard: Option<(usize, usize)>) -> Vec<Job> {
    match shard {
        Some((k, n)) => jobs.into_iter().filter(|j| j.index % n == k - 1).collect(),
        None => jobs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> EvalConfig {
        EvalConfig {
            episodes: 2,
            seed: 10,
            attack: "drift".into(),
            nominal_flights: 3,
            sweep_episodes: 2,
            rates_m_s: vec![5.0, 0.5],
            durations_steps: vec![25, 50],
            primary: "bocpd".into(),
            paper_episodes: 1,
            detectors: Vec::new(),
            scenario: "paper".into(),
            model: "test".into(),
            seed_ranges: [0, 1000, 2000],
            calibration_flights: 0,
            calibration_attacked: 0,
            tuning: None,
            ins_gnss_r_m: None,
        }
    }

    /// A simulator attack added after the sweep was designed (`ramp`) must
    /// not change what an existing configuration runs.
    #[test]
    fn the_attack_library_sweep_is_the_eight_original_attacks() {
        let all = jobs(&cfg()).unwrap();
        let mut groups: Vec<&str> = all
            .iter()
            .filter_map(|j| j.group.strip_prefix("attack:"))
            .collect();
        groups.dedup();
        assert_eq!(
            groups,
            [
                "drift",
                "jump",
                "const-velocity",
                "smooth-drift",
                "altitude",
                "time-push",
                "partial",
                "replay"
            ]
        );
        assert!(AttackKind::ALL.contains(&AttackKind::Ramp));
        assert!(!ATTACK_LIBRARY.contains(&AttackKind::Ramp));
        // Issue 13: ramp runs only in the drift-rate sweep's `ramp <a>` levels
        // (and mission comparison of the same levels).
        assert!(
            all.iter()
                .filter(|j| j.attack.as_deref() == Some("ramp"))
                .all(|j| j.group.starts_with("rate:ramp ") || j.group.starts_with("mission:"))
        );
        // The main attack may still be any attack.
        let ramp = EvalConfig {
            attack: "ramp".into(),
            ..cfg()
        };
        assert!(
            jobs(&ramp)
                .unwrap()
                .iter()
                .any(|j| j.group == "attacked" && j.attack.as_deref() == Some("ramp"))
        );
    }

    #[test]
    fn the_rate_sweep_has_the_ramp_levels_with_their_accelerations() {
        let c = cfg();
        let levels = rate_levels(&c);
        for a in RAMP_LEVELS_M_S2 {
            assert!(levels.contains(&format!("ramp {a}")), "{levels:?}");
        }
        let base = Scenario::paper().unwrap();
        let all = jobs(&c).unwrap();
        for a in RAMP_LEVELS_M_S2 {
            let js: Vec<&Job> = all
                .iter()
                .filter(|j| j.group == format!("rate:ramp {a}"))
                .collect();
            assert_eq!(js.len(), c.sweep_episodes);
            let s = job_scenario(&base, js[0]);
            assert_eq!(s.attack.ramp_accel_m_s2, a);
            // The direction (and the const-velocity speed) untouched.
            assert_eq!(s.attack.velocity_enu_m_s, base.attack.velocity_enu_m_s);
        }
    }

    /// Issue 14: the mission comparison is appended (every earlier job keeps its
    /// index, seed and JSON), flies each fallback on the seeds of its `none`
    /// (alarm-only) group, with the any-of as primary when the run has it.
    #[test]
    fn the_mission_comparison_is_appended_on_the_none_groups_seeds() {
        let mut c = cfg();
        c.detectors = vec![
            ("bocpd_dq".into(), String::new()),
            ("bocpd_dq|ins".into(), String::new()),
        ];
        let all = jobs(&c).unwrap();
        let first = all
            .iter()
            .position(|j| j.group.starts_with("mission:"))
            .unwrap();
        assert!(all[first..].iter().all(|j| j.group.starts_with("mission:")));
        for j in &all[..first] {
            assert!(j.response.is_none() && j.primary.is_none() && !j.keep_paths);
            let line = serde_json::to_string(j).unwrap();
            assert!(
                !line.contains("response") && !line.contains("keep_paths"),
                "{line}"
            );
        }
        for (level, _, _, _) in mission_levels(&c) {
            let none = mission_none_group(&c, &level);
            let seeds = |g: &str| -> Vec<u64> {
                all.iter()
                    .filter(|j| j.group == g)
                    .map(|j| j.seed)
                    .collect()
            };
            let base = seeds(&none);
            assert!(!base.is_empty(), "{none}");
            for fb in MISSION_FALLBACKS {
                let g = format!("mission:{fb}:{level}");
                assert_eq!(seeds(&g), base, "{g}");
                assert!(
                    all.iter()
                        .filter(|j| j.group == g)
                        .all(|j| j.primary.as_deref() == Some("bocpd_dq|ins")
                            && j.response.as_deref() == Some(fb))
                );
            }
        }
        let base = Scenario::paper().unwrap();
        let cv = all
            .iter()
            .find(|j| j.group == "mission:extnav:const-velocity 0.5")
            .unwrap();
        let s = job_scenario(&base, cv);
        let v = s.attack.velocity_enu_m_s;
        assert!(((v[0] * v[0] + v[1] * v[1]).sqrt() - 0.5).abs() < 1e-12);
    }
}
