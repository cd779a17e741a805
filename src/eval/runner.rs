//! The runner: one job flown in-process ([`super::episode::run_episode`],
//! with its nominal twin for the deviation) and turned into an
//! [`EpisodeRecord`]; all jobs on a pool of worker threads, results stored
//! by job index so the thread count never changes them.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use driftguard_sitl::gnss::AttackKind;
use driftguard_sitl::scenario::Scenario;

use super::episode::{EpisodeTrace, run_episode};
use super::jobs::job_scenario;
use super::records::{ERROR_GROWTH_S, FallbackRecord, Paths};
use super::{EpisodeRecord, EvalConfig, EvalError, Job};
use crate::agent::Model;
use crate::monitor::Policy;
use crate::monitor::detectors::{self, DetectorSpec};

/// Everything a run needs besides the configuration.
#[derive(Debug)]
pub struct EvalContext {
    /// The scene.
    pub scenario: Scenario,
    /// The agent.
    pub model: Model,
    /// Detector specifications (the table's order).
    pub specs: Vec<DetectorSpec>,
    /// The `ins` check's settings (the model's calibrated R).
    pub ins: crate::monitor::ins::InsConfig,
}

fn run_job(ctx: &EvalContext, primary: usize, job: &Job) -> Result<EpisodeRecord, EvalError> {
    let primary = match &job.primary {
        Some(label) => ctx
            .specs
            .iter()
            .position(|s| s.label() == label)
            .ok_or_else(|| EvalError::UnknownPrimary {
                primary: label.clone(),
                have: ctx.specs.iter().map(|s| s.label().to_string()).collect(),
            })?,
        None => primary,
    };
    let scenario = job_scenario(&ctx.scenario, job);
    let attack = match &job.attack {
        Some(a) => Some(a.parse::<AttackKind>().map_err(|e| EvalError::Invalid {
            flag: "--attack",
            reason: format!("{e}"),
        })?),
        None => None,
    };
    let policy = if let Some(spec) = &job.response {
        Policy::parse(spec).map_err(|e| EvalError::Invalid {
            flag: "--response",
            reason: e.to_string(),
        })?
    } else if job.fallback {
        Policy::parse("ekf-source").map_err(|e| EvalError::Invalid {
            flag: "--response",
            reason: e.to_string(),
        })?
    } else {
        Policy::alarm_only()
    };
    let fly = |attack: Option<AttackKind>, policy: Policy| -> Result<EpisodeTrace, EvalError> {
        run_episode(
            &scenario,
            &ctx.model,
            ctx.model.policy(),
            detectors::build_all(&ctx.specs)?,
            primary,
            policy,
            attack,
            job.seed,
            ctx.ins,
        )
        .map_err(|source| EvalError::Episode {
            index: job.index,
            seed: job.seed,
            source,
        })
    };
    let tr = fly(attack, policy)?;
    let twin = if job.twin && attack.is_some() {
        Some(fly(None, Policy::alarm_only())?)
    } else {
        None
    };
    let deviation_at_alarm_m = tr
        .first_alarm_step
        .iter()
        .map(|a| {
            let (a, twin) = (a.as_ref()?, twin.as_ref()?);
            let p = tr.truth_enu_m.get(*a)?;
            let q = twin.truth_enu_m.get(*a).or(twin.truth_enu_m.last())?;
            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
            Some(d)
        })
        .collect();
    let dist = |a: &[f64; 3], b: &[f64; 3]| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    let goal = [
        scenario.goal_enu_m.x,
        scenario.goal_enu_m.y,
        scenario.goal_enu_m.z,
    ];
    let final_goal_dist_m = tr.truth_enu_m.last().map_or(f64::NAN, |p| dist(p, &goal));
    let offset_rate_m_s = tr.onset_step.and_then(|o| {
        let window = match (job.attack.as_deref(), scenario.attack.duration_steps) {
            (Some("drift" | "smooth-drift" | "altitude" | "partial"), d) if d > 0 => d as usize,
            _ => 50,
        };
        let end = (o + window).min(tr.steps.checked_sub(1)?);
        if end <= o {
            return None;
        }
        let off = |t: usize| Some(dist(tr.perceived_enu_m.get(t)?, tr.truth_enu_m.get(t)?));
        Some((off(end)? - off(o)?) / ((end - o) as f64 * scenario.dt_s))
    });
    let fallback = job
        .response
        .as_ref()
        .map(|_| fallback_record(&tr, scenario.dt_s));
    let paths = job.keep_paths.then(|| {
        let h = |p: &[[f64; 3]]| -> Vec<[f32; 2]> {
            p.iter().map(|q| [q[0] as f32, q[1] as f32]).collect()
        };
        Paths {
            truth: h(&tr.truth_enu_m),
            spoofed: h(&tr.perceived_enu_m),
            nav: h(&tr.nav_enu_m),
        }
    });
    Ok(EpisodeRecord {
        fallback,
        paths,
        job: job.clone(),
        final_goal_dist_m,
        offset_rate_m_s,
        steps: tr.steps,
        onset_step: tr.onset_step,
        outcome: tr.outcome.to_string(),
        first_alarm_step: tr.first_alarm_step.clone(),
        deviation_at_alarm_m,
        fallback_step: tr.fallback_step,
        skipped_ticks: tr.skipped_ticks,
        q: job.keep_q.then(|| {
            tr.q.iter()
                .map(|&q| q.is_finite().then_some(q as f32))
                .collect()
        }),
    })
}

/// What the fallback of one traced episode did (see [`FallbackRecord`]).
fn fallback_record(tr: &EpisodeTrace, dt_s: f64) -> FallbackRecord {
    let us_to_s = |t: u64| t as f64 * 1e-6;
    let onset_s = tr.onset_step.map(|o| o as f64 * dt_s);
    let estimate_step = if tr.rollback.is_some() {
        tr.extnav_aiding_step
    } else {
        tr.fallback_step
    };
    let alarm_to_estimate_steps = match (tr.latch_step, estimate_step) {
        (Some(a), Some(e)) => Some(e.saturating_sub(a)),
        _ => None,
    };
    let herr = |t: usize| -> Option<f64> {
        let (e, p) = (tr.ins_estimate_enu_m.get(t)?, tr.truth_enu_m.get(t)?);
        let d = ((e[0] - p[0]).powi(2) + (e[1] - p[1]).powi(2)).sqrt();
        d.is_finite().then_some(d)
    };
    let at = |k: f64| -> Option<usize> {
        let r = tr.rollback_step?;
        let t = r + (k / dt_s).round() as usize;
        (t < tr.steps).then_some(t)
    };
    FallbackRecord {
        latch_step: tr.latch_step,
        alarm_to_estimate_steps,
        change_point_minus_onset_s: tr
            .rollback
            .and_then(|r| Some(us_to_s(r.change_point_us) - onset_s?)),
        reached_minus_onset_s: tr
            .rollback
            .and_then(|r| Some(us_to_s(r.reached_us) - onset_s?)),
        limited: tr.rollback.is_some_and(|r| r.limited),
        escalation_step: tr.escalation_step,
        gnss_applied_after_rollback: tr.gnss_applied_after_rollback,
        err_h_m: ERROR_GROWTH_S.iter().map(|&k| herr(at(k)?)).collect(),
        sigma_h_m: ERROR_GROWTH_S
            .iter()
            .map(|&k| {
                let s = *tr.ins_sigma_h_m.get(at(k)?)?;
                s.is_finite().then_some(s)
            })
            .collect(),
        final_err_h_m: tr.rollback.and_then(|_| herr(tr.steps.checked_sub(1)?)),
    }
}

/// Run `jobs` on `threads` workers; results by job index. `progress` is
/// called once per finished job (from the workers).
///
/// # Errors
/// The first failing job's error (by index).
pub fn run_jobs(
    ctx: &EvalContext,
    cfg: &EvalConfig,
    jobs: &[Job],
    threads: usize,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<EpisodeRecord>, EvalError> {
    let primary = ctx
        .specs
        .iter()
        .position(|s| s.label() == cfg.primary)
        .ok_or_else(|| EvalError::UnknownPrimary {
            primary: cfg.primary.clone(),
            have: ctx.specs.iter().map(|s| s.label().to_string()).collect(),
        })?;
    let next = AtomicUsize::new(0);
    let slots: Mutex<Vec<Option<Result<EpisodeRecord, EvalError>>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(job) = jobs.get(i) else { break };
                    let r = run_job(ctx, primary, job);
                    if let Ok(mut g) = slots.lock() {
                        g[i] = Some(r);
                    }
                    progress();
                }
            });
        }
    });
    let slots = slots.into_inner().unwrap_or_default();
    let mut out = Vec::with_capacity(jobs.len());
    for (i, r) in slots.into_iter().enumerate() {
        match r {
            Some(r) => out.push(r?),
            None => {
                return Err(EvalError::Invalid {
                    flag: "threads",
                    reason: format!("job {i} did not run"),
                });
            }
        }
    }
    Ok(out)
}
