//! Tests of BOCPD: both models against a brute-force recursion in
//! probability space, the conventions, the posterior's invariants (sums to
//! one, the change-point mass is H, pruning leaves the rest untouched), the
//! buffer bookkeeping against a plain implementation, the vectorised passes
//! against the scalar ones, and the tail merge against the exact posterior.

use std::f64::consts::PI;

use driftguard_sitl::rng;

use super::model::scalar_joint_update;
use super::posterior::{INITIAL_ROOM, grow_count_find};
use super::*;
use crate::detect::{DetectError, Detector, Sample, SkipReason};

/// Exact reference: the run-length recursion in probability space, full
/// support, each run's predictive recomputed from scratch from its own
/// values (no recursive statistics, no logs, no pruning).
/// Returns, per step t = 1..=T, P(l_t = l) for l = 0..=t.
fn brute_force(xs: &[f64], h: f64, pred: impl Fn(&[f64], f64) -> f64) -> Vec<Vec<f64>> {
    let mut post = vec![1.0];
    let mut out = Vec::new();
    for t in 0..xs.len() {
        let x = xs[t];
        let mut next = vec![0.0; t + 2];
        for (l, p) in post.iter().enumerate() {
            // run length l at time t (0-based count of values seen = t): values x[t−l..t]
            let seg = &xs[t - l..t];
            let joint = p * pred(seg, x);
            next[l + 1] += joint * (1.0 - h);
            next[0] += joint * h;
        }
        let z: f64 = next.iter().sum();
        for v in &mut next {
            *v /= z;
        }
        out.push(next.clone());
        post = next;
    }
    out
}

fn gauss_pred(mu0: f64, var0: f64, var: f64) -> impl Fn(&[f64], f64) -> f64 {
    move |seg: &[f64], x: f64| {
        let prec = 1.0 / var0 + seg.len() as f64 / var;
        let mean = (mu0 / var0 + seg.iter().sum::<f64>() / var) / prec;
        let v = var + 1.0 / prec;
        (-(x - mean).powi(2) / (2.0 * v)).exp() / (2.0 * PI * v).sqrt()
    }
}

fn student_pred(mu0: f64, k0: f64, a0: f64, b0: f64) -> impl Fn(&[f64], f64) -> f64 {
    move |seg: &[f64], x: f64| {
        let n = seg.len() as f64;
        let mean = if n > 0.0 {
            seg.iter().sum::<f64>() / n
        } else {
            0.0
        };
        let ss: f64 = seg.iter().map(|v| (v - mean).powi(2)).sum();
        let k = k0 + n;
        let mu = (k0 * mu0 + n * mean) / k;
        let a = a0 + n / 2.0;
        let b = b0 + 0.5 * ss + k0 * n * (mean - mu0).powi(2) / (2.0 * k);
        let nu = 2.0 * a;
        let s2 = b * (k + 1.0) / (a * k);
        let c = (crate::detect::special::ln_gamma((nu + 1.0) / 2.0)
            - crate::detect::special::ln_gamma(nu / 2.0))
        .exp();
        c / (nu * PI * s2).sqrt() * (1.0 + (x - mu).powi(2) / (nu * s2)).powf(-(nu + 1.0) / 2.0)
    }
}

fn series(seed: u64, n: usize) -> Vec<f64> {
    let mut r = rng::seeded(seed);
    (0..n)
        .map(|i| {
            let m = if (i / 15) % 2 == 0 { 0.0 } else { 2.5 };
            m + rng::gaussian(&mut r)
        })
        .collect()
}

fn unpruned(h: f64) -> BocpdConfig {
    BocpdConfig {
        hazard: h,
        prune: 0.0,
        ..BocpdConfig::default()
    }
}

fn check_against<M: ConjugateModel>(d: &mut Bocpd<M>, xs: &[f64], reference: &[Vec<f64>]) {
    for (t, x) in xs.iter().enumerate() {
        d.observe(*x).unwrap();
        let post: Vec<(u64, f64)> = d.posterior().collect();
        assert_eq!(post.len(), t + 2, "support after step {}", t + 1);
        for (l, lp) in post {
            let want = reference[t][l as usize];
            assert!(
                (lp.exp() - want).abs() < 1e-9,
                "t={} l={l}: {} vs {want}",
                t + 1,
                lp.exp()
            );
        }
        // MAP matches the reference's argmax (ties to the shortest).
        let mut best = 0;
        for l in 0..reference[t].len() {
            if reference[t][l] > reference[t][best] {
                best = l;
            }
        }
        assert_eq!(d.map_run_length(), best as u64, "MAP at t={}", t + 1);
    }
}

#[test]
fn model_a_matches_brute_force() {
    for seed in 0..4 {
        let xs = series(seed, 60);
        let h = 0.05;
        let reference = brute_force(&xs, h, gauss_pred(0.3, 4.0, 1.0));
        let mut d = Bocpd::new(
            GaussianKnownVariance::new(0.3, 4.0, 1.0).unwrap(),
            unpruned(h),
        )
        .unwrap();
        check_against(&mut d, &xs, &reference);
    }
}

#[test]
fn model_b_matches_brute_force() {
    for seed in 10..13 {
        let xs = series(seed, 50);
        let h = 0.02;
        let reference = brute_force(&xs, h, student_pred(0.5, 0.7, 1.5, 2.0));
        let mut d = Bocpd::new(NormalGamma::new(0.5, 0.7, 1.5, 2.0).unwrap(), unpruned(h)).unwrap();
        check_against(&mut d, &xs, &reference);
    }
}

#[test]
fn conventions_before_and_after_the_first_value() {
    let mut d = Bocpd::new(
        GaussianKnownVariance::new(0.0, 1.0, 1.0).unwrap(),
        unpruned(0.1),
    )
    .unwrap();
    assert_eq!(d.posterior().collect::<Vec<_>>(), vec![(0, 0.0)]);
    d.observe(0.4).unwrap();
    let p: Vec<(u64, f64)> = d.posterior().collect();
    assert_eq!(p.len(), 2);
    assert!((p[0].1.exp() - 0.1).abs() < 1e-15);
    assert!((p[1].1.exp() - 0.9).abs() < 1e-15);
    assert_eq!(d.map_run_length(), 1);
    // The new run holds the prior: the next predictive of run 0 is the prior's.
    let prior = d.model().prior();
    assert_eq!(d.stats[d.head], prior);
}

#[test]
fn change_point_mass_is_always_the_hazard() {
    let xs = series(3, 200);
    let mut d = Bocpd::new(
        GaussianKnownVariance::new(0.0, 4.0, 1.0).unwrap(),
        BocpdConfig::default(),
    )
    .unwrap();
    for x in xs {
        d.observe(x).unwrap();
        let (l, lp) = d.posterior().next().unwrap();
        assert_eq!(l, 0);
        assert!((lp.exp() - 0.01).abs() < 1e-15);
    }
}

#[test]
fn property_sums_to_one_and_support_grows_by_one() {
    for seed in 0..20 {
        let mut r = rng::seeded(100 + seed);
        let h = 0.001 + 0.2 * rng::uniform(&mut r);
        let mut d = Bocpd::new(
            GaussianKnownVariance::new(0.0, 2.0, 0.5).unwrap(),
            unpruned(h),
        )
        .unwrap();
        for t in 1..=150u64 {
            let x = 3.0 * rng::gaussian(&mut r);
            d.observe(x).unwrap();
            assert_eq!(d.support() as u64, t + 1);
            let total: f64 = d.posterior().map(|(_, lp)| lp.exp()).sum();
            assert!((total - 1.0).abs() < 1e-12, "seed {seed} t {t}: {total}");
            let lens: Vec<u64> = d.posterior().map(|(l, _)| l).collect();
            assert_eq!(lens, (0..=t).collect::<Vec<_>>());
        }
    }
}

#[test]
fn property_pruning_changes_nothing_above_the_threshold() {
    for seed in 0..10 {
        let xs = series(200 + seed, 400);
        let model = GaussianKnownVariance::new(0.0, 4.0, 1.0).unwrap();
        let mut full = Bocpd::new(model.clone(), unpruned(0.01)).unwrap();
        let mut pruned = Bocpd::new(model, BocpdConfig::default()).unwrap();
        let mut ever_pruned = false;
        let mut worst = 0.0_f64;
        for x in &xs {
            // One step from the same state: pruning drops exactly the runs
            // below the threshold and leaves the others bit for bit.
            let mut one = full.clone();
            one.cfg.prune = 1e-10;
            one.log_prune = 1e-10_f64.ln();
            full.observe(*x).unwrap();
            one.observe(*x).unwrap();
            let f: Vec<(u64, f64)> = full.posterior().collect();
            let above: Vec<(u64, f64)> = f
                .iter()
                .copied()
                .filter(|&(l, lp)| lp.exp() >= 1e-10 || l == 0 || l == full.map_run_length())
                .collect();
            assert_eq!(one.posterior().collect::<Vec<_>>(), above);
            // Pruned all along: close to the exact posterior everywhere.
            // Not equal: a run pruned at < 1e-10 can regrow in the exact
            // posterior later (here segments alternate every 15 steps, so
            // old runs regain support), and the kept runs then carry its
            // share.
            pruned.observe(*x).unwrap();
            let p: Vec<(u64, f64)> = pruned.posterior().collect();
            ever_pruned |= p.len() < f.len();
            let mut j = 0;
            let mut tv = 0.0;
            for &(l, lp) in &f {
                while j < p.len() && p[j].0 < l {
                    j += 1;
                }
                if j < p.len() && p[j].0 == l {
                    tv += (p[j].1.exp() - lp.exp()).abs();
                } else {
                    tv += lp.exp();
                }
            }
            worst = worst.max(tv);
            let total: f64 = p.iter().map(|(_, lp)| lp.exp()).sum();
            assert!((total - 1.0).abs() < 1e-7);
            assert_eq!(pruned.map_run_length(), full.map_run_length());
        }
        assert!(ever_pruned);
        assert!(pruned.support() < 400);
        // Measured: worst total variation 4e-8..1.7e-7 over these seeds.
        assert!(worst < 1e-6, "seed {seed}: total variation {worst}");
    }
}

/// A plain pruned BOCPD (one Vec of hypotheses, `retain`), to check the
/// detector's bookkeeping (dying tail, the window moved and grown, compaction) on a long
/// stream where all of it happens.
#[test]
fn pruned_bookkeeping_matches_a_plain_implementation() {
    let model = GaussianKnownVariance::new(0.0, 4.0, 1.0).unwrap();
    let mut d = Bocpd::new(model.clone(), BocpdConfig::default()).unwrap();
    let (log_h, log_1mh, log_prune) = (0.01_f64.ln(), (-0.01_f64).ln_1p(), 1e-10_f64.ln());
    // (run length, ln p, stats), shortest first.
    let mut plain = vec![(0u64, 0.0_f64, model.prior())];
    let mut r = rng::seeded(11);
    let mut most = 0;
    for i in 0..6000usize {
        // Switches every 500 steps, and a burst of outliers now and then
        // so that runs die in the middle too (not only the oldest).
        let mut x = if (i / 500) % 2 == 0 { 0.0 } else { 3.0 } + rng::gaussian(&mut r);
        if i % 777 == 5 {
            x += 8.0;
        }
        d.observe(x).unwrap();
        most = most.max(d.support());
        let a: Vec<f64> = plain
            .iter()
            .map(|(l, lp, s)| lp + model.log_predictive(s, *l, x))
            .collect();
        let m = a.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v));
        let ln_s = m + a.iter().map(|v| (v - m).exp()).sum::<f64>().ln();
        let best = a.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v)) - ln_s + log_1mh;
        let mut next = vec![(0u64, log_h, model.prior())];
        for ((l, _, s), ai) in plain.iter().zip(&a) {
            let v = ai - ln_s + log_1mh;
            if v >= log_prune || v == best {
                let mut s = *s;
                model.update(&mut s, *l, x);
                next.push((l + 1, v, s));
            }
        }
        plain = next;
        let got: Vec<(u64, f64)> = d.posterior().collect();
        assert_eq!(got.len(), plain.len(), "support at step {}", i + 1);
        for ((l, lp), (pl, plp, _)) in got.iter().zip(&plain) {
            assert_eq!(l, pl);
            assert!((lp - plp).abs() < 1e-9, "step {} run {l}", i + 1);
        }
    }
    assert!(d.support() < 600);
    // Memory: the buffers stay within twice the largest support plus the initial room.
    assert!(
        d.begin.len() <= 2 * most + INITIAL_ROOM,
        "{} vs {most}",
        d.begin.len()
    );
}

#[test]
fn model_a_batch_paths_equal_the_scalar_ones() {
    let mut m = GaussianKnownVariance::new(0.5, 2.0, 0.7).unwrap();
    m.prepare(45);
    let mut r = rng::seeded(21);
    let t = 45u64;
    // Consecutive counts (the fast path, several lengths for the 4-lane
    // tail) and counts with holes (the fallback).
    let mut cases: Vec<Vec<u64>> = [1u64, 3, 4, 9, 30]
        .iter()
        .map(|&len| (0..len).map(|n| t - n).collect())
        .collect();
    cases.push(vec![t, t - 3, t - 11, t - 12, t - 30, t - 39]);
    for begin in cases {
        let stats: Vec<GaussianStats> = begin
            .iter()
            .map(|_| GaussianStats {
                mean: rng::gaussian(&mut r),
            })
            .collect();
        let lp: Vec<f64> = stats.iter().map(|_| -rng::uniform(&mut r) * 20.0).collect();
        let x = rng::gaussian(&mut r);
        let want: Vec<f64> = stats
            .iter()
            .zip(&lp)
            .zip(&begin)
            .map(|((s, l), b)| l + m.log_predictive(s, t - b, x))
            .collect();
        let mut one = stats.clone();
        for (s, b) in one.iter_mut().zip(&begin) {
            m.update(s, t - b, x);
        }
        // The fused pass: same joint, same max, `next` = updated, input untouched.
        let before = stats.clone();
        let mut out = vec![0.0; stats.len()];
        let mut next = vec![m.prior(); stats.len()];
        let max = m.joint_update_batch(&stats, t, &begin, &lp, x, &mut out, &mut next);
        assert_eq!(out, want);
        assert_eq!(max, want.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b)));
        assert_eq!(next, one);
        assert_eq!(stats, before);
        // And the generic default gives the same.
        let mut out2 = vec![0.0; stats.len()];
        let mut next2 = vec![m.prior(); stats.len()];
        let max2 = scalar_joint_update(&m, &stats, t, &begin, &lp, x, &mut out2, &mut next2);
        assert_eq!((out2, next2, max2), (out, next, max));
    }
}

#[test]
fn fused_scan_equals_the_plain_one() {
    let mut r = rng::seeded(5);
    for n in [0usize, 1, 3, 4, 5, 7, 8, 9, 16, 17, 31, 260] {
        // Few distinct values, so ties are common.
        let a: Vec<f64> = (0..n)
            .map(|_| (rng::uniform(&mut r) * 4.0).floor())
            .collect();
        for target in [0.0, 1.0, 3.0, 9.0] {
            let mut lp = vec![0.0; n];
            let (count, first) = grow_count_find(&mut lp, &a, 1.5, 0.0, target);
            let want: Vec<f64> = a.iter().map(|v| v - 1.5).collect();
            assert_eq!(lp, want);
            assert_eq!(count, want.iter().filter(|&&v| v < 0.0).count());
            let want_first = a.iter().position(|&v| v == target).unwrap_or(0);
            assert_eq!(first, want_first, "n {n} target {target}");
        }
    }
}

#[test]
fn detects_a_mean_shift_and_not_before() {
    let mut r = rng::seeded(7);
    let model = GaussianKnownVariance::new(0.0, 4.0, 1.0).unwrap();
    let mut d = Bocpd::new(model, BocpdConfig::default()).unwrap();
    let mut first = None;
    for t in 1..=600u64 {
        let x = if t > 300 { 3.0 } else { 0.0 } + rng::gaussian(&mut r);
        let v = d.update(&Sample::scalar(x));
        if v.alarm && first.is_none() {
            first = Some(t);
        }
    }
    let first = first.unwrap();
    assert!((301..=310).contains(&first), "first alarm at {first}");
}

#[test]
fn non_finite_values_are_skipped() {
    let model = GaussianKnownVariance::new(0.0, 4.0, 1.0).unwrap();
    let mut d = Bocpd::new(model, BocpdConfig::default()).unwrap();
    d.observe(0.1).unwrap();
    let before: Vec<_> = d.posterior().collect();
    let v = d.update(&Sample::scalar(f64::NAN));
    assert_eq!(v.skipped, Some(SkipReason::NonFinite));
    assert!(!v.alarm);
    assert_eq!(d.posterior().collect::<Vec<_>>(), before);
    assert_eq!(d.steps(), 1);
}

#[test]
fn reset_restores_the_initial_state() {
    let model = GaussianKnownVariance::new(0.0, 4.0, 1.0).unwrap();
    let mut d = Bocpd::new(model, BocpdConfig::default()).unwrap();
    let xs = series(1, 50);
    let run =
        |d: &mut BocpdGaussian| -> Vec<u64> { xs.iter().map(|x| d.observe(*x).unwrap()).collect() };
    let a = run(&mut d);
    d.reset();
    assert_eq!(d.steps(), 0);
    assert_eq!(run(&mut d), a);
}

#[test]
fn merge_guard_keeps_mass_and_bounds_support() {
    let model = GaussianKnownVariance::new(0.0, 4.0, 1.0).unwrap();
    let cfg = BocpdConfig {
        max_support: Some(20),
        prune: 0.0,
        ..BocpdConfig::default()
    };
    let mut d = Bocpd::new(model, cfg).unwrap();
    for x in series(5, 100) {
        d.observe(x).unwrap();
        assert!(d.support() <= 20);
        let total: f64 = d.posterior().map(|(_, lp)| lp.exp()).sum();
        assert!((total - 1.0).abs() < 1e-12);
    }
}

/// The tail merge against the exact posterior (no horizon, no pruning) on a
/// long seeded stream with a change after a long run: per step, the total
/// variation between the exact distribution coarsened to {0, …, H, > H} and
/// the merged one; the MAP run lengths and the alarms.
fn tail_against_exact<M: ConjugateModel>(
    model: M,
    hazard: f64,
    horizon: u64,
    xs: &[f64],
) -> (f64, usize, usize, usize, f64) {
    let exact_cfg = BocpdConfig {
        hazard,
        prune: 0.0,
        horizon: None,
        ..BocpdConfig::default()
    };
    let cfg = BocpdConfig {
        hazard,
        horizon: Some(horizon),
        ..BocpdConfig::default()
    };
    let mut exact = Bocpd::new(model.clone(), exact_cfg).unwrap();
    let mut merged = Bocpd::new(model, cfg).unwrap();
    let (mut worst, mut map_diff, mut alarm_diff, mut tail_steps) = (0.0_f64, 0, 0, 0);
    let mut worst_tie = 0.0_f64;
    for x in xs {
        exact.observe(*x).unwrap();
        merged.observe(*x).unwrap();
        assert!(merged.support() as u64 <= horizon + 2);
        let mut coarse = vec![0.0; usize::try_from(horizon).unwrap() + 2];
        for (l, lp) in exact.posterior() {
            coarse[usize::try_from(l.min(horizon + 1)).unwrap()] += lp.exp();
        }
        let mut tv = 0.0;
        let mut seen = vec![false; coarse.len()];
        for (l, lp) in merged.posterior() {
            let i = usize::try_from(l.min(horizon + 1)).unwrap();
            tv += (coarse[i] - lp.exp()).abs();
            seen[i] = true;
        }
        tv += coarse
            .iter()
            .zip(&seen)
            .filter(|(_, s)| !**s)
            .map(|(c, _)| c)
            .sum::<f64>();
        worst = worst.max(tv);
        tail_steps += usize::from(merged.tail().is_some());
        if exact.map_run_length() != merged.map_run_length() {
            // A near-tie: the exact posterior at the merged MAP is close to its max.
            let at = |l: u64| {
                exact
                    .posterior()
                    .find(|(k, _)| *k == l)
                    .map_or(f64::NEG_INFINITY, |(_, lp)| lp)
            };
            let gap = at(exact.map_run_length()) - at(merged.map_run_length());
            worst_tie = worst_tie.max(gap);
        }
        map_diff += usize::from(exact.map_run_length() != merged.map_run_length());
        alarm_diff += usize::from(exact.update_verdict_alarm() != merged.update_verdict_alarm());
    }
    (worst, map_diff, alarm_diff, tail_steps, worst_tie)
}

impl<M: ConjugateModel> Bocpd<M> {
    fn update_verdict_alarm(&self) -> bool {
        self.verdict().alarm
    }
}

fn long_stream(seed: u64, segments: &[(usize, f64)], sd: f64) -> Vec<f64> {
    let mut r = rng::seeded(seed);
    segments
        .iter()
        .flat_map(|&(n, m)| vec![m; n])
        .map(|m| m + sd * rng::gaussian(&mut r))
        .collect()
}

#[test]
fn tail_merge_tracks_the_exact_posterior_model_a() {
    for (seed, hazard) in [(1u64, 1e-3), (2, 1e-3), (3, 1e-2)] {
        // 4000 stationary ticks, then a shift (a change after a long run), then back.
        let xs = long_stream(seed, &[(4000, 0.0), (600, 2.0), (1400, 0.0)], 1.0);
        let model = GaussianKnownVariance::new(0.0, 1.0, 1.0).unwrap();
        let (tv, map_diff, alarm_diff, tail_steps, tie) =
            tail_against_exact(model, hazard, 1000, &xs);
        eprintln!(
            "model A seed {seed} h {hazard}: tv {tv:.3e}, MAP differs {map_diff}, alarms differ {alarm_diff} (of {} steps, {tail_steps} with a tail), worst tie {tie:.3e}",
            xs.len()
        );
        assert!(tail_steps > 3000);
        // Measured: tv 3.0e-2, 1.4e-2, 7.1e-3; MAP and alarms identical at h = 1e-3,
        // 10 MAP (3 alarm) differences at h = 1e-2, all near-ties.
        assert!(tv < 0.05, "seed {seed}: total variation {tv}");
        assert!(tie < 0.05, "seed {seed}: MAP gap {tie}");
        assert!(map_diff <= 20 && alarm_diff <= map_diff);
    }
}

#[test]
fn tail_merge_tracks_the_exact_posterior_model_b() {
    let xs = long_stream(4, &[(2500, 0.0), (400, 1.5), (600, 0.0)], 1.0);
    let model = NormalGamma::new(0.0, 1.0, 1.0, 1.0).unwrap();
    let (tv, map_diff, alarm_diff, tail_steps, tie) = tail_against_exact(model, 1e-3, 1000, &xs);
    eprintln!(
        "model B: tv {tv:.3e}, MAP differs {map_diff}, alarms differ {alarm_diff} ({tail_steps} steps with a tail), worst tie {tie:.3e}"
    );
    assert!(tail_steps > 1500);
    assert!(tv < 0.05 && tie < 0.05);
    assert!(map_diff <= 20 && alarm_diff <= map_diff);
}

#[test]
fn invalid_parameters_are_refused() {
    let model = GaussianKnownVariance::new(0.0, 4.0, 1.0).unwrap();
    for h in [0.0, 1.0, -0.1, f64::NAN] {
        let cfg = BocpdConfig {
            hazard: h,
            ..BocpdConfig::default()
        };
        assert!(matches!(
            Bocpd::new(model.clone(), cfg),
            Err(DetectError::InvalidParameter { name: "hazard", .. })
        ));
    }
    assert!(matches!(
        GaussianKnownVariance::new(0.0, 0.0, 1.0),
        Err(DetectError::InvalidParameter { name: "var0", .. })
    ));
    assert!(matches!(
        NormalGamma::new(0.0, 1.0, -1.0, 1.0),
        Err(DetectError::InvalidParameter { name: "alpha0", .. })
    ));
}
