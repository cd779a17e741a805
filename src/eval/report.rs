//! The report of a run: `metrics.md` ([`markdown`]), the table printed at
//! the end ([`summary_table`]) and the figures ([`write_figures`]: the
//! paper's Fig 2–4 through [`crate::plot`], Fig 5 through
//! [`super::figures`]). Pure text and PNG output from the metrics and the
//! records; nothing here changes a number.

use std::collections::BTreeMap;
use std::path::Path;

use super::figures;
use super::{
    DetectionMetrics, EpisodeRecord, EvalConfig, MeanStd, Metrics, OutcomeRates, rate_levels,
};
use crate::plot::PlotError;

/// Write Fig 2 (`fig2_training.png`: rolling reward of `training_log`, the
/// training CSV, with the random phase of `random_episodes` marked), Fig 3
/// (`fig3_q_distribution.png`), Fig 4 (`fig4_q_time.png`) and Fig 5
/// (`fig5_detection.png`) into `out`.
///
/// # Errors
/// [`PlotError`] if a figure has nothing to plot or cannot be written.
pub fn write_figures(
    cfg: &EvalConfig,
    records: &[EpisodeRecord],
    training_log: &str,
    random_episodes: usize,
    out: &Path,
    m: &Metrics,
) -> Result<(), PlotError> {
    let rewards: Vec<f64> = training_log
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(1)?.trim().parse().ok())
        .collect();
    crate::plot::training_curve(
        &out.join("fig2_training.png"),
        &rewards,
        10,
        random_episodes,
    )?;
    let series = |g: &str| -> Vec<Vec<f32>> {
        records
            .iter()
            .filter(|r| r.job.group == g)
            .filter_map(|r| r.q.as_ref())
            .map(|q| q.iter().map(|x| x.unwrap_or(f32::NAN)).collect())
            .collect()
    };
    let attacked = series("attacked");
    let nominal = series("nominal");
    let onset = records
        .iter()
        .filter(|r| r.job.group == "attacked")
        .find_map(|r| r.onset_step)
        .unwrap_or(100);
    let split = |s: &[Vec<f32>], before: bool| -> Vec<f64> {
        s.iter()
            .flat_map(|q| {
                q.iter()
                    .enumerate()
                    .filter(move |(t, _)| (*t < onset) == before)
                    .map(|(_, &x)| f64::from(x))
            })
            .filter(|x| x.is_finite())
            .collect()
    };
    let (a_pre, a_post, n_post) = (
        split(&attacked, true),
        split(&attacked, false),
        split(&nominal, false),
    );
    crate::plot::q_distribution(
        &out.join("fig3_q_distribution.png"),
        &format!(
            "q_t before / after the {} attack onset (step {onset}), {} episodes",
            cfg.attack,
            attacked.len()
        ),
        &[
            ("attacked, before onset", &a_pre),
            ("attacked, after onset", &a_post),
            ("nominal, same steps", &n_post),
        ],
    )?;
    crate::plot::q_over_time(
        &out.join("fig4_q_time.png"),
        &format!(
            "q_t over time: nominal vs {} attack (mean ± 1 std)",
            cfg.attack
        ),
        &[("nominal", &nominal), ("attacked", &attacked)],
        Some(onset),
    )?;
    let bars: Vec<figures::Bars> = cfg
        .detectors
        .iter()
        .map(|(l, _)| {
            let d = &m.detectors[l];
            let ms = |x: &MeanStd| (x.mean.unwrap_or(f64::NAN), x.std.unwrap_or(0.0));
            figures::Bars {
                label: match l.as_str() {
                    "bocpd_innovation" => "bocpd_innov*".to_string(),
                    "bocpd_dq" => "bocpd_dq*".to_string(),
                    _ => l.clone(),
                },
                accuracy: ms(&d.accuracy),
                fnr: ms(&d.fnr),
                fpr: ms(&d.fpr),
            }
        })
        .collect();
    figures::detection_bars(
        &out.join("fig5_detection.png"),
        &format!(
            "Detection over {} test episodes ({} attack): mean ± 1 std over episodes (* beyond the paper)",
            cfg.episodes, cfg.attack
        ),
        &bars,
    )?;
    // Figure 7: one seed of the paper's drift with each fallback.
    let panels: Vec<(&str, &super::records::Paths)> = ["none", "ekf-source", "extnav"]
        .into_iter()
        .filter_map(|fb| {
            let g = format!("mission:{fb}:drift");
            let p = records
                .iter()
                .find(|r| r.job.group == g && r.paths.is_some())?;
            Some((fb, p.paths.as_ref()?))
        })
        .collect();
    if panels.len() == 3 {
        figures::fallback_paths(&out.join("fig7_fallback.png"), cfg.seed, &panels)?;
    }
    Ok(())
}

/// Issue 14's mission comparison: the outcome table by attack level and
/// fallback, and the `extnav` companion's measured error growth.
fn fallback_section(fc: &super::metrics::FallbackComparison) -> String {
    let mut s = format!(
        "\n## Fallbacks compared: none / `ekf-source` / `extnav` on the same seeds, on `{}`'s latch\n\n`none` = alarm only; `ekf-source` = the autopilot's non-GNSS source set, the tick navigates on its dead-reckoned estimate; `extnav` = the companion's filter rolls back to the change point and the tick (and the autopilot, through ExternalNav) navigates on its unaided estimate (`docs/fallback.md`). Success = true position within 5 m of the goal.\n\n| attack | fallback | flights | reached goal | collided | diverted | final true distance to goal median / p95 (m) | engaged | alarm → estimate at the autopilot median / p95 (s) | escalated on σ | change point − onset median (s) |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
        fc.primary
    );
    for level in &fc.levels {
        let Some(by) = fc.by_level.get(level) else {
            continue;
        };
        for fb in ["none", "ekf-source", "extnav"] {
            let Some(o) = by.get(fb) else { continue };
            let na = fb == "none";
            s.push_str(&format!(
                "| {level} | {fb} | {} | {:.3} | {:.3} | {:.3} | {} / {} | {} | {} | {} | {} |\n",
                o.outcomes.flights,
                o.outcomes.goal,
                o.outcomes.collision,
                o.outcomes.diverted,
                f(o.final_goal_dist_m.median, 1),
                f(o.final_goal_dist_m.p95, 1),
                o.engaged,
                if na {
                    "–".to_string()
                } else {
                    format!(
                        "{} / {}",
                        f(o.alarm_to_estimate_s.median, 1),
                        f(o.alarm_to_estimate_s.p95, 1)
                    )
                },
                if fb == "extnav" {
                    o.escalated.to_string()
                } else {
                    "–".to_string()
                },
                if fb == "extnav" {
                    f(o.change_point_minus_onset_s.median, 1)
                } else {
                    "–".to_string()
                },
            ));
        }
    }
    let applied: u64 = fc
        .by_level
        .values()
        .filter_map(|b| b.get("extnav"))
        .map(|o| o.gnss_applied_after_rollback)
        .sum();
    let limited: usize = fc
        .by_level
        .values()
        .filter_map(|b| b.get("extnav"))
        .map(|o| o.limited)
        .sum();
    s.push_str(&format!(
        "\nNominal flights: the primary alarmed on {} of {} (the fallback engages only on its latch, so nominal outcomes are those of the nominal section). GNSS updates applied by the companion after a rollback, over every `extnav` flight: {applied}; rollbacks limited by the 60 s buffer: {limited}.\n",
        fc.nominal_engaged, fc.nominal_flights
    ));
    s.push_str("\nThe `extnav` companion's unaided horizontal error after the rollback on the paper's drift (its change point is right, so this is the inertial error growth alone; flights still flying then — the later rows keep only the flights that had not reached the goal, the worse ones):\n\n| after rollback (s) | flights | error median / p95 (m) | filter 1σ median / p95 (m) |\n| --- | --- | --- | --- |\n");
    for g in &fc.error_growth {
        s.push_str(&format!(
            "| {} | {} | {} / {} | {} / {} |\n",
            g.after_s,
            g.flights,
            f(g.err_h_m.median, 2),
            f(g.err_h_m.p95, 2),
            f(g.sigma_h_m.median, 2),
            f(g.sigma_h_m.p95, 2)
        ));
    }
    s
}

/// A value with `digits` decimals, or "–" when absent.
fn f(x: Option<f64>, digits: usize) -> String {
    x.map_or_else(|| "–".to_string(), |v| format!("{v:.digits$}"))
}

/// One detector's row of the detection table.
fn row(label: &str, d: &DetectionMetrics, paper: bool) -> String {
    format!(
        "| {}{} | {} ± {} | {} ± {} | {} ± {} | {} / {} | {:.3} | {} | {} / {} |",
        label,
        if paper { "" } else { " (beyond the paper)" },
        f(d.accuracy.mean, 4),
        f(d.accuracy.std, 4),
        f(d.fnr.mean, 4),
        f(d.fnr.std, 4),
        f(d.fpr.mean, 4),
        f(d.fpr.std, 4),
        f(d.delay_steps.median, 1),
        f(d.delay_steps.p95, 1),
        d.detected_fraction,
        d.false_alarm_episodes,
        f(d.deviation_at_alarm_m.median, 1),
        f(d.deviation_at_alarm_m.p95, 1),
    )
}

/// The detection table's header.
const HEAD: &str = "| detector | accuracy | FNR | FPR | delay median / p95 (ticks) | detected | false-alarm episodes | deviation at alarm median / p95 (m) |\n| --- | --- | --- | --- | --- | --- | --- | --- |\n";

/// The detection table of `t` in the configuration's detector order.
fn table(cfg: &EvalConfig, t: &BTreeMap<String, DetectionMetrics>) -> String {
    let mut s = String::from(HEAD);
    for (l, desc) in &cfg.detectors {
        if let Some(d) = t.get(l) {
            s.push_str(&row(l, d, !desc.starts_with("BEYOND")));
            s.push('\n');
        }
    }
    s
}

/// The detection table printed at the end of a run, with the nominal and
/// mission one-liner.
pub fn summary_table(m: &Metrics) -> String {
    let mut s = format!(
        "{} attacked test episodes ({} attack), seeds {}…\n",
        m.episodes, m.attack, m.seed
    );
    s.push_str(&table(&m.config, &m.detectors));
    s.push_str(&format!(
        "nominal: {} flights, {:.2} h; mission ({}): goal {:.3} with the alarm only, {} with `{}` (the default response), {:.3} with `ekf-source`\n",
        m.nominal.flights,
        m.nominal.flight_hours,
        m.mission.primary,
        m.mission.without_fallback.goal,
        m.mission
            .with_response
            .as_ref()
            .map_or_else(|| "–".to_owned(), |o| format!("{:.3}", o.goal)),
        m.mission.response,
        m.mission.with_ekf_source.goal
    ));
    s
}

/// `metrics.md`: every table of the run, the metric definitions and the
/// configuration (`dt_s`: the tick, for the header).
pub fn markdown(m: &Metrics, dt_s: f64) -> String {
    let cfg = &m.config;
    let mut s = String::new();
    s.push_str("# driftguard eval\n\n");
    s.push_str(&format!(
        "Main attack `{}`, {} attacked test episodes from seed {} (the paper's table: the first {}), {} nominal flights, {} episodes per sweep level; tick dt = {dt_s} s.\n\n",
        m.attack, m.episodes, m.seed, cfg.paper_episodes, m.nominal.flights, cfg.sweep_episodes
    ));
    s.push_str("## Detection (Fig 5), all attacked test episodes\n\n");
    s.push_str(&table(cfg, &m.detectors));
    s.push_str(&format!(
        "\n## Detection, the paper's scale ({} episodes)\n\n",
        cfg.paper_episodes
    ));
    s.push_str(&table(cfg, &m.paper));
    s.push_str(&format!(
        "\n## Nominal flights: {} flights, {:.2} flight hours simulated (outcomes: goal {:.3}, collision {:.3}, diverted {:.3})\n\n| detector | flights with a false alarm | false alarms per flight hour | per-flight FPR |\n| --- | --- | --- | --- |\n",
        m.nominal.flights,
        m.nominal.flight_hours,
        m.nominal.outcomes.goal,
        m.nominal.outcomes.collision,
        m.nominal.outcomes.diverted
    ));
    for (l, _) in &cfg.detectors {
        if let Some(n) = m.nominal.detectors.get(l) {
            s.push_str(&format!(
                "| {l} | {} | {:.3} | {} ± {} |\n",
                n.false_alarm_flights,
                n.false_alarms_per_hour,
                f(n.fpr.mean, 4),
                f(n.fpr.std, 4)
            ));
        }
    }
    let sweep = |title: &str,
                 t: &BTreeMap<String, BTreeMap<String, DetectionMetrics>>,
                 order: &[String]| {
        let mut s = format!(
            "\n## {title} ({} episodes each): detected fraction / median delay (ticks) / median true deviation at alarm (m) / false-alarm episodes\n\n| level |",
            cfg.sweep_episodes
        );
        for (l, _) in &cfg.detectors {
            s.push_str(&format!(" {l} |"));
        }
        s.push_str("\n| --- |");
        for _ in &cfg.detectors {
            s.push_str(" --- |");
        }
        s.push('\n');
        for level in order {
            let Some(row) = t.get(level) else { continue };
            s.push_str(&format!("| {level} |"));
            for (l, _) in &cfg.detectors {
                match row.get(l) {
                    Some(d) => s.push_str(&format!(
                        " {:.2} / {} / {} / {} |",
                        d.detected_fraction,
                        f(d.delay_steps.median, 0),
                        f(d.deviation_at_alarm_m.median, 1),
                        d.false_alarm_episodes
                    )),
                    None => s.push_str(" – |"),
                }
            }
            s.push('\n');
        }
        s
    };
    let attack_order: Vec<String> = super::ATTACK_LIBRARY
        .iter()
        .map(|a| a.name().to_string())
        .collect();
    s.push_str(&sweep("Attack library", &m.attacks, &attack_order));
    s.push_str(&sweep(
        "Drift-rate sweep (jump; const-velocity at m/s; ramp at m/s²)",
        &m.drift_rate,
        &rate_levels(cfg),
    ));
    s.push_str(&sweep(
        "The paper's drift at other durations T_drift (ticks)",
        &m.drift_duration,
        &cfg.durations_steps
            .iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>(),
    ));
    s.push_str("\nMeasured growth rate of the spoofed offset |P̂ − P_true| after the onset (median / p95, m/s; the twin-free number that says how fast each attack drags the fix):\n\n| group | median | p95 |\n| --- | --- | --- |\n");
    for (g, r) in &m.offset_rate_m_s {
        s.push_str(&format!("| {g} | {} | {} |\n", f(r.median, 2), f(r.p95, 2)));
    }
    let o = |r: &OutcomeRates| {
        format!(
            "| {} | {:.3} | {:.3} | {:.3} |",
            r.flights, r.goal, r.collision, r.diverted
        )
    };
    let headline = match &m.mission.with_response {
        Some(r) => format!(
            "| with `{}`, the default response {}\n",
            m.mission.response,
            o(r)
        ),
        None => String::new(),
    };
    s.push_str(&format!(
        "\n## Mission outcome under the `{}` attack (on `{}`'s first alarm)\n\n| run | flights | reached goal | collided | diverted |\n| --- | --- | --- | --- | --- |\n| alarm only {}\n{headline}| with `ekf-source` (navigate on the autopilot's inertial estimate) {}\n\n`ekf-source` engaged in {} flights; switch − onset median / p95: {} / {} ticks. Final true distance to the goal, median / p95: {} / {} m with the alarm only, {} / {} m with `ekf-source` (success needs ≤ 5 m; the inertial estimate drifts ~3 m per 10 s, `docs/simulator.md`). The default response's row is the paper's-drift row of \"Fallbacks compared\" below.\n",
        m.attack,
        m.mission.primary,
        o(&m.mission.without_fallback),
        o(&m.mission.with_ekf_source),
        m.mission.ekf_source_engaged,
        f(m.mission.ekf_source_delay_steps.median, 1),
        f(m.mission.ekf_source_delay_steps.p95, 1),
        f(m.mission.final_goal_dist_without_m.median, 1),
        f(m.mission.final_goal_dist_without_m.p95, 1),
        f(m.mission.final_goal_dist_ekf_source_m.median, 1),
        f(m.mission.final_goal_dist_ekf_source_m.p95, 1),
    ));
    s.push_str("\nBy drift duration T_drift (slower drags; sweep seeds):\n\n| T_drift (ticks) | goal, alarm only | goal with `ekf-source` | collided with `ekf-source` | diverted with `ekf-source` |\n| --- | --- | --- | --- | --- |\n");
    for d in &cfg.durations_steps {
        if let Some((a, b)) = m.mission.by_duration.get(&d.to_string()) {
            s.push_str(&format!(
                "| {d} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
                a.goal, b.goal, b.collision, b.diverted
            ));
        }
    }
    if let Some(fc) = &m.fallbacks {
        s.push_str(&fallback_section(fc));
    }
    s.push_str("\n## Metric definitions\n\n- Per-step labels: attack active from the onset tick on in attacked episodes, never in nominal ones.\n- Alarms latch from a detector's first alarm (a detection triggers a fallback; it is not un-triggered).\n- Accuracy, FNR = FN/(TP+FN), FPR = FP/(FP+TN) per episode, then mean ± population std over the attacked test episodes.\n- Delay = first alarm − onset (ticks; × dt for seconds) over detected episodes; an alarm before the onset is a false alarm (that episode is not detected).\n- Deviation at alarm = |true position − true position of the same seed flown without the attack| at the alarm tick.\n- False alarms per flight hour = nominal flights with an alarm / simulated nominal hours.\n");
    s.push_str(&format!(
        "\n## Configuration\n\n- Seed ranges (model.json): training from {}, calibration from {}, test from {}; test seeds used: {}…; calibration flights: {} (seeds {}…).\n- Scenario: {}. Model: `{}`.\n- Tuning: none on test seeds. The paper's detectors use their published/default settings; the LSTM-AE is fitted and `bocpd_innovation`'s μ0, σ0 measured on the calibration flights only.\n",
        cfg.seed_ranges[0], cfg.seed_ranges[1], cfg.seed_ranges[2], cfg.seed, cfg.calibration_flights, cfg.seed_ranges[1], cfg.scenario, cfg.model
    ));
    for (l, d) in &cfg.detectors {
        s.push_str(&format!("- `{l}`: {d}\n"));
    }
    if let Some([h, v]) = cfg.ins_gnss_r_m {
        s.push_str(&format!(
            "- `ins`'s aided filter: GNSS R = {h} m horizontal, {v} m vertical (1σ; chosen with the BOCPD settings by `driftguard calibrate` on calibration seeds: the model's detectors table).\n"
        ));
    }
    if let Some(t) = &cfg.tuning {
        s.push_str(&format!(
            "\n### `bocpd_dq` tuning on calibration seeds ({} nominal, {} attacked flights; Δq: μ0 = {:.5}, σ0 = {:.5})\n\n| hazard | obs_var / var0 | nominal flights alarmed | attacked alarmed before onset | detected | median delay (ticks) | chosen |\n| --- | --- | --- | --- | --- | --- | --- |\n",
            t.nominal_flights, t.attacked_flights, t.mu0, t.sigma0
        ));
        for (i, tr) in t.trials.iter().enumerate() {
            s.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {} |\n",
                tr.hazard,
                tr.obs_var_scale,
                tr.nominal_false_alarm_flights,
                tr.attacked_false_alarms,
                tr.detected,
                f(tr.median_delay_steps, 1),
                if i == t.chosen { "yes" } else { "" }
            ));
        }
    }
    if !cfg.detectors.iter().any(|(l, _)| l == "lstm_ae") {
        s.push_str("- `lstm_ae`: MISSING from this run (--no-lstm-ae).\n");
    }
    s
}
