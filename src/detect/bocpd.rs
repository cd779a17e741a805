//! Bayesian online change-point detection (BOCPD): the paper's Algorithm 1
//! (eq 15–19), after Adams & MacKay 2007 (arXiv 0710.3742), in log space with
//! pruning.
//!
//! # The recursion (eq 16 and 19)
//! With a constant hazard H, after observing x_t:
//!
//! ```text
//! a_l          = ln P(l_{t−1} = l | x_1:t−1) + ln p(x_t | run l)        (predictive, eq 18)
//! ln S         = logsumexp_l a_l
//! P(l_t = l+1) = exp(a_l − ln S) · (1 − H)                                 (growth, eq 19)
//! P(l_t = 0)   = Σ_l exp(a_l − ln S) · H = H                               (change point, eq 19)
//! ```
//!
//! so P(l_t = 0 | x_1:t) is exactly H at every step: it carries no
//! information and is never the alarm signal. The alarm is the paper's: the
//! most probable run length l̂_t = argmax_l P(l_t = l | x_1:t) is at most τ,
//! once more than `warmup` (w) observations have been seen.
//!
//! # Conventions
//! - Before any data the posterior is P(l_0 = 0) = 1.
//! - After the t-th value (t = 1, 2, …) the posterior has support 0..=t
//!   (less after pruning).
//! - Run length l after step t means the current segment is x_{t−l+1..t};
//!   its sufficient statistics summarise exactly those l values. The new run
//!   (length 0) created at step t holds the prior, not x_t: x_t was explained
//!   by the predictive of the run it ended, and the new segment starts with
//!   x_{t+1}. (This is Adams & MacKay's and hildensia's convention.)
//! - Ties for the MAP run length go to the shortest run.
//!
//! # Models
//! - [`GaussianKnownVariance`] (model A, the paper's): x ~ N(μ, σ²) with σ²
//!   known and prior μ ~ N(μ0, σ0²). After n values the mean's posterior is
//!   N(μ_n, σ_n²) with 1/σ_n² = 1/σ0² + n/σ² and μ_n = σ_n² (μ0/σ0² + Σx/σ²),
//!   updated recursively; predictive N(μ_n, σ² + σ_n²) (eq 18). The paper's
//!   eq 17 (the running mean) is the σ0² → ∞ limit of this update.
//! - [`NormalGamma`] (model B): Normal-Gamma prior (μ0, κ0, α0, β0) on mean and
//!   precision; predictive Student-t with 2α_n degrees of freedom, location
//!   μ_n and scale² β_n (κ_n + 1) / (α_n κ_n) (Murphy 2007, "Conjugate
//!   Bayesian analysis of the Gaussian distribution", eq 110); updates
//!   κ ← κ + 1, μ ← (κμ + x)/(κ + 1), α ← α + 1/2, β ← β + κ(x − μ)²/(2(κ + 1)).
//!
//! # Pruning and memory
//! Run lengths whose posterior falls below `prune` (default 1e-10) are
//! dropped after each step, except the new run (length 0) and the MAP run.
//! The kept probabilities are left exactly as computed (not renormalised), so
//! pruning changes nothing above the threshold at that step; the next step's
//! normalisation absorbs the dropped mass. Because the prior mass of run
//! length l decays like (1 − H)^l, the support stays bounded (a few hundred
//! hypotheses at H = 1/100) on streams of any length. No hard cap on run
//! length is applied. An optional last-resort guard (`max_support`, off by
//! default) bounds memory even for pathological settings: when more
//! hypotheses survive than it allows, the longest runs are merged — their
//! mass added (log-sum-exp) to the longest run that is kept, whose own
//! statistics are kept. That is an approximation and is off unless asked for.
//!
//! Buffers are reused: after the support has reached its largest size, a step
//! allocates nothing.

use super::fastmath::sum_exp_below;
use super::{DetectError, Detector, Diagnostics, Sample, SkipReason, Verdict, check_param};
use std::f64::consts::PI;

/// A conjugate observation model: per-run sufficient statistics, the
/// predictive log-density of the next value, and the update by one value.
pub trait ConjugateModel: Clone {
    /// Sufficient statistics of one run (plus cached predictive constants).
    type Stats: Copy + std::fmt::Debug + PartialEq;
    /// The statistics of an empty run (the prior).
    fn prior(&self) -> Self::Stats;
    /// Called once per step, before any predictive, with the longest run
    /// length alive: lets a model extend constants it caches per run length.
    fn prepare(&mut self, _longest_run: u64) {}
    /// ln p(x | the run's statistics).
    fn log_predictive(&self, stats: &Self::Stats, x: f64) -> f64;
    /// Add x to the run.
    fn update(&self, stats: &mut Self::Stats, x: f64);
    /// `out[i] = lp[i] + log_predictive(&stats[i], x)` for all i (the three
    /// slices have the same length; `stats` ordered longest run first, run
    /// lengths strictly decreasing); returns the max of `out`. Models
    /// override it to vectorise; the result must equal the default's.
    fn joint_batch(&self, stats: &[Self::Stats], lp: &[f64], x: f64, out: &mut [f64]) -> f64 {
        for ((a, l), s) in out.iter_mut().zip(lp).zip(stats) {
            *a = l + self.log_predictive(s, x);
        }
        max4(out)
    }
    /// `update(s, x)` for every s (same ordering as [`Self::joint_batch`]).
    fn update_batch(&self, stats: &mut [Self::Stats], x: f64) {
        for s in stats {
            self.update(s, x);
        }
    }
    /// [`Self::joint_batch`] and, into `next` (same length), every run's
    /// statistics after absorbing x, leaving `stats` as it was (so a step
    /// that is refused changes nothing). Returns the max of `out`. Models
    /// override it to do both in one pass; the results must equal the
    /// default's.
    fn joint_update_batch(
        &self,
        stats: &[Self::Stats],
        lp: &[f64],
        x: f64,
        out: &mut [f64],
        next: &mut [Self::Stats],
    ) -> f64 {
        let max = self.joint_batch(stats, lp, x, out);
        next.copy_from_slice(stats);
        self.update_batch(next, x);
        max
    }
}

/// The max of `v` (−∞ when empty; NaNs ignored), in four independent lanes
/// so no single compare chain runs through the whole slice.
pub fn max4(v: &[f64]) -> f64 {
    let mut m = [f64::NEG_INFINITY; 4];
    let mut chunks = v.chunks_exact(4);
    for c in &mut chunks {
        for (mj, &x) in m.iter_mut().zip(c) {
            if x > *mj {
                *mj = x;
            }
        }
    }
    let mut best = f64::NEG_INFINITY;
    for &x in m.iter().chain(chunks.remainder()) {
        if x > best {
            best = x;
        }
    }
    best
}

/// `lp[i] = a[i] − shift` for all i (equal lengths); returns how many of the
/// results are below `log_prune`. Four lanes, no branches, so it vectorises.
fn grow_and_count(lp: &mut [f64], a: &[f64], shift: f64, log_prune: f64) -> usize {
    let mut count = [0usize; 4];
    let (lp4, lp_rest) = lp.as_chunks_mut::<4>();
    let (a4, a_rest) = a.as_chunks::<4>();
    for (l, v) in lp4.iter_mut().zip(a4) {
        for ((lj, vj), cj) in l.iter_mut().zip(v).zip(count.iter_mut()) {
            *lj = vj - shift;
            *cj += usize::from(*lj < log_prune);
        }
    }
    let mut total = count.iter().sum::<usize>();
    for (l, v) in lp_rest.iter_mut().zip(a_rest) {
        *l = v - shift;
        total += usize::from(*l < log_prune);
    }
    total
}

/// The last index i with `v[i] == target` (0 when there is none): scans
/// eight-wide blocks from the end with a branch-free test per block, then
/// locates the hit inside the block.
pub fn last_index_of(v: &[f64], target: f64) -> usize {
    let (head, blocks) = v.as_rchunks::<8>();
    for (k, b) in blocks.iter().enumerate().rev() {
        if b.iter().fold(false, |hit, &a| hit | (a == target)) {
            let j = b.iter().rposition(|&a| a == target).unwrap_or(0);
            return head.len() + 8 * k + j;
        }
    }
    head.iter().rposition(|&a| a == target).unwrap_or(0)
}

/// Model A: known observation variance σ², Gaussian prior N(μ0, σ0²) on the
/// mean; predictive N(μ_n, σ² + σ_n²).
///
/// The predictive variance depends on the run's count n only, not on its
/// data, so its constants (−½ ln(2π(σ² + σ_n²)), 1/(2(σ² + σ_n²)) and the
/// update gain) are cached per n in a table that grows with the longest run
/// alive (bounded by pruning): no logarithm per hypothesis per step.
#[derive(Debug, Clone)]
pub struct GaussianKnownVariance {
    mu0: f64,
    var0: f64,
    obs_var: f64,
    /// Per count n, the three [`GaussianKnownVariance::constants`] in
    /// separate columns (log_norm, inv_two_var, gain), so that a run of
    /// consecutive counts reads them as contiguous slices.
    table: [Vec<f64>; 3],
}

/// Per-run statistics of [`GaussianKnownVariance`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaussianStats {
    /// Posterior mean of the segment mean, μ_n.
    pub mean: f64,
    /// Values in the run, n.
    pub n: usize,
}

impl GaussianKnownVariance {
    /// Build model A.
    ///
    /// # Errors
    /// `mu0` not finite, or `var0` / `obs_var` not finite and positive.
    pub fn new(mu0: f64, var0: f64, obs_var: f64) -> Result<Self, DetectError> {
        check_param("mu0", mu0, mu0.is_finite(), "must be finite")?;
        check_param(
            "var0",
            var0,
            var0.is_finite() && var0 > 0.0,
            "must be finite and > 0",
        )?;
        check_param(
            "obs-var",
            obs_var,
            obs_var.is_finite() && obs_var > 0.0,
            "must be finite and > 0",
        )?;
        Ok(Self {
            mu0,
            var0,
            obs_var,
            table: [Vec::new(), Vec::new(), Vec::new()],
        })
    }

    /// Prior mean μ0.
    pub fn mu0(&self) -> f64 {
        self.mu0
    }

    /// Prior variance σ0².
    pub fn var0(&self) -> f64 {
        self.var0
    }

    /// Observation variance σ².
    pub fn obs_var(&self) -> f64 {
        self.obs_var
    }

    /// The constants of a run holding n values: with 1/σ_n² = 1/σ0² + n/σ²,
    /// [−½ ln(2π(σ² + σ_n²)), 1/(2(σ² + σ_n²)), (1/σ²)/(1/σ0² + (n+1)/σ²)];
    /// the last is the gain of the update μ_{n+1} = μ_n + gain·(x − μ_n).
    pub fn constants(&self, n: usize) -> [f64; 3] {
        let obs_prec = 1.0 / self.obs_var;
        let prec = 1.0 / self.var0 + n as f64 * obs_prec;
        let var = self.obs_var + 1.0 / prec;
        [
            -0.5 * (2.0 * PI * var).ln(),
            0.5 / var,
            obs_prec / (prec + obs_prec),
        ]
    }

    #[inline]
    fn lookup(&self, n: usize) -> [f64; 3] {
        match (
            self.table[0].get(n),
            self.table[1].get(n),
            self.table[2].get(n),
        ) {
            (Some(&a), Some(&b), Some(&c)) => [a, b, c],
            _ => self.constants(n),
        }
    }

    /// When the runs' counts are consecutive (n0, n0 − 1, …) and cached,
    /// the table rows for them, as slices in increasing n (iterate them in
    /// reverse alongside the runs).
    fn rows(&self, stats: &[GaussianStats]) -> Option<(&[f64], &[f64], &[f64])> {
        let first = stats.first()?.n;
        let last = stats.last()?.n;
        // Counts strictly decrease along `stats`, so this span means consecutive.
        if first - last + 1 != stats.len() || first >= self.table[0].len() {
            return None;
        }
        Some((
            &self.table[0][last..=first],
            &self.table[1][last..=first],
            &self.table[2][last..=first],
        ))
    }
}

impl ConjugateModel for GaussianKnownVariance {
    type Stats = GaussianStats;

    fn prior(&self) -> GaussianStats {
        GaussianStats {
            mean: self.mu0,
            n: 0,
        }
    }

    fn prepare(&mut self, longest_run: u64) {
        let need = usize::try_from(longest_run)
            .unwrap_or(usize::MAX)
            .saturating_add(2);
        while self.table[0].len() < need {
            let c = self.constants(self.table[0].len());
            for (col, v) in self.table.iter_mut().zip(c) {
                col.push(v);
            }
        }
    }

    #[inline]
    fn log_predictive(&self, s: &GaussianStats, x: f64) -> f64 {
        let [log_norm, inv_two_var, _] = self.lookup(s.n);
        let d = x - s.mean;
        log_norm - d * d * inv_two_var
    }

    #[inline]
    fn update(&self, s: &mut GaussianStats, x: f64) {
        let [_, _, gain] = self.lookup(s.n);
        s.mean += gain * (x - s.mean);
        s.n += 1;
    }

    fn joint_batch(&self, stats: &[GaussianStats], lp: &[f64], x: f64, out: &mut [f64]) -> f64 {
        match self.rows(stats) {
            Some((log_norm, inv_two_var, _)) => {
                let rows = log_norm.iter().rev().zip(inv_two_var.iter().rev());
                for (((a, l), s), (ln, iv)) in out.iter_mut().zip(lp).zip(stats).zip(rows) {
                    let d = x - s.mean;
                    *a = l + (ln - d * d * iv);
                }
            }
            None => {
                for ((a, l), s) in out.iter_mut().zip(lp).zip(stats) {
                    *a = l + self.log_predictive(s, x);
                }
            }
        }
        max4(out)
    }

    fn joint_update_batch(
        &self,
        stats: &[GaussianStats],
        lp: &[f64],
        x: f64,
        out: &mut [f64],
        next: &mut [GaussianStats],
    ) -> f64 {
        let Some((log_norm, inv_two_var, gain)) = self.rows(stats) else {
            let max = self.joint_batch(stats, lp, x, out);
            next.copy_from_slice(stats);
            self.update_batch(next, x);
            return max;
        };
        // The predictive and the update share d = x − μ_n.
        let rows = log_norm
            .iter()
            .rev()
            .zip(inv_two_var.iter().rev())
            .zip(gain.iter().rev());
        let runs = out.iter_mut().zip(lp).zip(stats).zip(next.iter_mut());
        for ((((a, l), s), nx), ((ln, iv), g)) in runs.zip(rows) {
            let d = x - s.mean;
            *a = l + (ln - d * d * iv);
            *nx = GaussianStats {
                mean: s.mean + g * d,
                n: s.n + 1,
            };
        }
        max4(out)
    }

    fn update_batch(&self, stats: &mut [GaussianStats], x: f64) {
        let gains = match self.rows(stats) {
            Some((_, _, g)) => g,
            None => {
                for s in stats {
                    self.update(s, x);
                }
                return;
            }
        };
        for (s, g) in stats.iter_mut().zip(gains.iter().rev()) {
            s.mean += g * (x - s.mean);
            s.n += 1;
        }
    }
}

/// Model B: Normal-Gamma prior on mean and precision; Student-t predictive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalGamma {
    /// Prior location μ0.
    pub mu0: f64,
    /// Prior pseudo-count on the mean κ0.
    pub kappa0: f64,
    /// Prior shape α0 of the precision.
    pub alpha0: f64,
    /// Prior rate β0 of the precision.
    pub beta0: f64,
}

/// Per-run statistics of [`NormalGamma`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalGammaStats {
    /// μ_n.
    pub mu: f64,
    /// κ_n.
    pub kappa: f64,
    /// α_n.
    pub alpha: f64,
    /// β_n.
    pub beta: f64,
    /// Cached ln Γ(α + ½) − ln Γ(α) − ½ ln(2α π s²) with s² the squared scale.
    log_norm: f64,
    /// Cached 1 / (2α s²).
    inv_nu_scale2: f64,
}

impl NormalGamma {
    /// Build model B.
    ///
    /// # Errors
    /// `mu0` not finite, or `kappa0`, `alpha0`, `beta0` not finite and positive.
    pub fn new(mu0: f64, kappa0: f64, alpha0: f64, beta0: f64) -> Result<Self, DetectError> {
        check_param("mu0", mu0, mu0.is_finite(), "must be finite")?;
        for (name, v) in [("kappa0", kappa0), ("alpha0", alpha0), ("beta0", beta0)] {
            check_param(name, v, v.is_finite() && v > 0.0, "must be finite and > 0")?;
        }
        Ok(Self {
            mu0,
            kappa0,
            alpha0,
            beta0,
        })
    }

    fn stats(mu: f64, kappa: f64, alpha: f64, beta: f64) -> NormalGammaStats {
        use super::special::ln_gamma;
        let nu = 2.0 * alpha;
        let scale2 = beta * (kappa + 1.0) / (alpha * kappa);
        NormalGammaStats {
            mu,
            kappa,
            alpha,
            beta,
            log_norm: ln_gamma(alpha + 0.5) - ln_gamma(alpha) - 0.5 * (nu * PI * scale2).ln(),
            inv_nu_scale2: 1.0 / (nu * scale2),
        }
    }
}

impl ConjugateModel for NormalGamma {
    type Stats = NormalGammaStats;

    fn prior(&self) -> NormalGammaStats {
        Self::stats(self.mu0, self.kappa0, self.alpha0, self.beta0)
    }

    #[inline]
    fn log_predictive(&self, s: &NormalGammaStats, x: f64) -> f64 {
        // Student-t: Γ((ν+1)/2)/(Γ(ν/2) √(νπ) s) · (1 + (x−μ)²/(ν s²))^{−(ν+1)/2}, ν = 2α.
        let d = x - s.mu;
        s.log_norm - (s.alpha + 0.5) * (d * d * s.inv_nu_scale2).ln_1p()
    }

    #[inline]
    fn update(&self, s: &mut NormalGammaStats, x: f64) {
        let d = x - s.mu;
        let kappa = s.kappa + 1.0;
        let mu = (s.kappa * s.mu + x) / kappa;
        let alpha = s.alpha + 0.5;
        let beta = s.beta + s.kappa * d * d / (2.0 * kappa);
        *s = Self::stats(mu, kappa, alpha, beta);
    }
}

/// BOCPD settings shared by both models.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BocpdConfig {
    /// Constant hazard H ∈ (0, 1).
    pub hazard: f64,
    /// Alarm when l̂_t ≤ τ.
    pub tau: u64,
    /// No alarm during the first `warmup` observations.
    pub warmup: u64,
    /// Prune run lengths whose posterior is below this (0 disables pruning).
    pub prune: f64,
    /// Last-resort guard on the number of hypotheses (see module docs); `None`
    /// (the default) means no guard.
    pub max_support: Option<usize>,
}

impl Default for BocpdConfig {
    fn default() -> Self {
        Self {
            hazard: 0.01,
            tau: 10,
            warmup: 50,
            prune: 1e-10,
            max_support: None,
        }
    }
}

/// The BOCPD detector over a conjugate model `M`.
///
/// Hypotheses are stored oldest first (longest run first); each remembers
/// the step at which its run began, so growing every run by one costs
/// nothing and the new run is a push at the end.
#[derive(Debug, Clone)]
pub struct Bocpd<M: ConjugateModel> {
    model: M,
    cfg: BocpdConfig,
    log_h: f64,
    log_1mh: f64,
    log_prune: f64,
    /// Observations consumed, t.
    t: u64,
    /// For each hypothesis, the step after which its run began: run length = t − begin.
    begin: Vec<u64>,
    /// ln P(l_t = t − begin[i] | x_1:t).
    log_prob: Vec<f64>,
    stats: Vec<M::Stats>,
    /// Double buffer for `stats`: the fused pass writes the updated
    /// statistics here; swapped in once the step is accepted.
    stats_next: Vec<M::Stats>,
    /// Scratch: the joint a_l of the step being computed.
    scratch: Vec<f64>,
    /// Entries before `head` are dead (pruned as a prefix, the common case:
    /// old runs dying after a change); they are dropped in bulk once they
    /// outnumber the live ones, so a prefix prune costs no memmove per step.
    head: usize,
    /// Index (into the vectors) of the MAP hypothesis.
    map_index: usize,
}

impl<M: ConjugateModel> Bocpd<M> {
    /// A detector in its initial state P(l_0 = 0) = 1.
    ///
    /// # Errors
    /// Hazard outside (0, 1), prune outside [0, 1), or `max_support` < 2.
    pub fn new(model: M, cfg: BocpdConfig) -> Result<Self, DetectError> {
        check_param(
            "hazard",
            cfg.hazard,
            cfg.hazard > 0.0 && cfg.hazard < 1.0,
            "must be in (0, 1)",
        )?;
        check_param(
            "prune",
            cfg.prune,
            (0.0..1.0).contains(&cfg.prune),
            "must be in [0, 1)",
        )?;
        if let Some(m) = cfg.max_support {
            check_param("max-support", m as f64, m >= 2, "must be at least 2")?;
        }
        let mut d = Self {
            model,
            cfg,
            log_h: cfg.hazard.ln(),
            log_1mh: (-cfg.hazard).ln_1p(),
            log_prune: if cfg.prune > 0.0 {
                cfg.prune.ln()
            } else {
                f64::NEG_INFINITY
            },
            t: 0,
            begin: Vec::new(),
            log_prob: Vec::new(),
            stats: Vec::new(),
            stats_next: Vec::new(),
            scratch: Vec::new(),
            head: 0,
            map_index: 0,
        };
        d.reset();
        Ok(d)
    }

    /// The settings.
    pub fn config(&self) -> &BocpdConfig {
        &self.cfg
    }

    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// Observations consumed since the last reset (t).
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// Number of run-length hypotheses currently kept.
    pub fn support(&self) -> usize {
        self.begin.len() - self.head
    }

    /// The most probable run length l̂_t (ties to the shortest).
    pub fn map_run_length(&self) -> u64 {
        self.begin.get(self.map_index).map_or(0, |b| self.t - b)
    }

    /// The posterior probability of l̂_t.
    pub fn map_prob(&self) -> f64 {
        self.log_prob.get(self.map_index).map_or(1.0, |l| l.exp())
    }

    /// The kept posterior as (run length, ln probability), shortest run first.
    pub fn posterior(&self) -> impl Iterator<Item = (u64, f64)> + '_ {
        let h = self.head;
        self.begin[h..]
            .iter()
            .zip(self.log_prob[h..].iter())
            .rev()
            .map(|(b, lp)| (self.t - b, *lp))
    }

    /// Consume one value and return l̂_t. A non-finite `x` is ignored
    /// (state unchanged) and `None` returned; so is an `x` to which every
    /// hypothesis gives zero density.
    pub fn observe(&mut self, x: f64) -> Option<u64> {
        if !x.is_finite() {
            return None;
        }
        let h = self.head;
        let longest = self.begin.get(h).map_or(0, |b| self.t - b);
        self.model.prepare(longest);
        let n = self.begin.len() - h;
        if self.scratch.len() < n {
            self.scratch.resize(n, 0.0);
        }
        let model = &self.model;
        let log_prob = &mut self.log_prob[h..];
        let prior = self.model.prior();
        self.stats_next.resize(self.stats.len(), prior);
        let stats = &self.stats[h..];
        let next = &mut self.stats_next[h..];
        let scratch = &mut self.scratch[..n];

        // Pass 1: the joint a_l = ln P(l_{t−1} = l) + ln p(x | run l), and its max.
        // The runs' updated statistics (eq 17) go to `next` in the same pass.
        let max = model.joint_update_batch(stats, log_prob, x, scratch, next);
        // Pass 2: ln S = logsumexp a_l (the max term is e^0 = 1, so sum ≥ 1).
        let sum = sum_exp_below(scratch, max);
        if !(max.is_finite() && sum.is_finite() && sum >= 1.0) {
            // Every hypothesis gives x zero density, or a NaN crept in:
            // nothing sensible to learn from x, keep the state as it is.
            return None;
        }
        // Accepted: the runs' statistics now include x (eq 17).
        std::mem::swap(&mut self.stats, &mut self.stats_next);
        let shift = max + sum.ln() - self.log_1mh;

        // Pass 3: growth probabilities (eq 19), the MAP (newest wins ties)
        // and what pruning would drop.
        let log_prune = self.log_prune;
        // One pass: ln P(l_t = l + 1) = a_l − shift, counting the prunable.
        let mut prunable = grow_and_count(log_prob, scratch, shift, log_prune);
        // The MAP is where a_l = max (the newest such run on ties).
        let best_i = last_index_of(scratch, max);
        let best = log_prob.get(best_i).copied().unwrap_or(f64::NEG_INFINITY);
        let mut lead = log_prob
            .iter()
            .position(|&v| v >= log_prune)
            .unwrap_or(log_prob.len());
        // The MAP hypothesis is never pruned.
        if best < log_prune {
            prunable -= 1;
            lead = lead.min(best_i);
        }
        let mut map = h + best_i;
        if prunable == lead {
            // Only a prefix dies: move the head.
            self.head += lead;
        } else {
            // General case: compact the live entries to the front.
            let mut w = 0;
            for i in h..self.begin.len() {
                let keep = self.log_prob[i] >= log_prune || i == h + best_i;
                if keep {
                    if i == h + best_i {
                        map = w;
                    }
                    self.begin[w] = self.begin[i];
                    self.log_prob[w] = self.log_prob[i];
                    self.stats[w] = self.stats[i];
                    w += 1;
                }
            }
            self.begin.truncate(w);
            self.log_prob.truncate(w);
            self.stats.truncate(w);
            self.head = 0;
        }
        // Drop a dead prefix in bulk once it outnumbers the live entries.
        let live = self.begin.len() - self.head;
        if self.head >= 64 && self.head >= live {
            let k = self.head;
            self.begin.drain(..k);
            self.log_prob.drain(..k);
            self.stats.drain(..k);
            self.head = 0;
            map -= k;
        }
        self.t += 1;
        // The new run: probability H, the prior's statistics.
        self.begin.push(self.t);
        self.log_prob.push(self.log_h);
        self.stats.push(self.model.prior());
        if self.log_h >= best {
            map = self.begin.len() - 1;
        }
        self.map_index = map;
        if let Some(cap) = self.cfg.max_support {
            self.merge_tail(cap);
        }
        Some(self.map_run_length())
    }

    /// The last-resort guard: fold the longest runs into the longest kept one.
    fn merge_tail(&mut self, cap: usize) {
        if self.support() <= cap {
            return;
        }
        // Drop the dead prefix first so the live entries start at 0.
        let h = self.head;
        self.begin.drain(..h);
        self.log_prob.drain(..h);
        self.stats.drain(..h);
        self.head = 0;
        let n = self.begin.len();
        let k = n - cap; // entries 0..k are merged into entry k
        let max = self.log_prob[..=k]
            .iter()
            .fold(f64::NEG_INFINITY, |m, &v| m.max(v));
        let sum: f64 = self.log_prob[..=k].iter().map(|v| (v - max).exp()).sum();
        self.log_prob[k] = max + sum.ln();
        self.begin.drain(..k);
        self.log_prob.drain(..k);
        self.stats.drain(..k);
        // Recompute the MAP (merging may have changed it).
        let mut best = f64::NEG_INFINITY;
        for (i, &lp) in self.log_prob.iter().enumerate() {
            if lp >= best {
                best = lp;
                self.map_index = i;
            }
        }
    }

    fn verdict(&self) -> Verdict {
        let map = self.map_run_length();
        Verdict {
            alarm: self.t > self.cfg.warmup && map <= self.cfg.tau,
            skipped: None,
            diagnostics: Diagnostics::Bocpd {
                map_run_length: map,
                map_prob: self.map_prob(),
                support: self.support(),
                steps: self.t,
            },
        }
    }
}

impl<M: ConjugateModel> Detector for Bocpd<M> {
    fn update(&mut self, sample: &Sample) -> Verdict {
        match self.observe(sample.value) {
            Some(_) => self.verdict(),
            None => Verdict::skipped(SkipReason::NonFinite),
        }
    }

    fn reset(&mut self) {
        self.t = 0;
        self.head = 0;
        self.begin.clear();
        self.log_prob.clear();
        self.stats.clear();
        self.stats_next.clear();
        self.begin.push(0);
        self.log_prob.push(0.0);
        self.stats.push(self.model.prior());
        self.map_index = 0;
    }

    fn name(&self) -> &'static str {
        "bocpd"
    }
}

/// The known-variance BOCPD of the paper.
pub type BocpdGaussian = Bocpd<GaussianKnownVariance>;
/// The Student-t BOCPD.
pub type BocpdStudent = Bocpd<NormalGamma>;

#[cfg(test)]
mod tests {
    use super::*;
    use driftguard_sitl::rng;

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
            let mut d =
                Bocpd::new(NormalGamma::new(0.5, 0.7, 1.5, 2.0).unwrap(), unpruned(h)).unwrap();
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
        assert_eq!(*d.stats.last().unwrap(), prior);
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
    /// detector's bookkeeping (dead prefix, bulk drops, compaction) on a long
    /// stream where all of it happens.
    #[test]
    fn pruned_bookkeeping_matches_a_plain_implementation() {
        let model = GaussianKnownVariance::new(0.0, 4.0, 1.0).unwrap();
        let mut d = Bocpd::new(model.clone(), BocpdConfig::default()).unwrap();
        let (log_h, log_1mh, log_prune) = (0.01_f64.ln(), (-0.01_f64).ln_1p(), 1e-10_f64.ln());
        // (run length, ln p, stats), shortest first.
        let mut plain = vec![(0u64, 0.0_f64, model.prior())];
        let mut r = rng::seeded(11);
        for i in 0..6000usize {
            // Switches every 500 steps, and a burst of outliers now and then
            // so that runs die in the middle too (not only as a prefix).
            let mut x = if (i / 500) % 2 == 0 { 0.0 } else { 3.0 } + rng::gaussian(&mut r);
            if i % 777 == 5 {
                x += 8.0;
            }
            d.observe(x).unwrap();
            let a: Vec<f64> = plain
                .iter()
                .map(|(_, lp, s)| lp + model.log_predictive(s, x))
                .collect();
            let m = a.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v));
            let ln_s = m + a.iter().map(|v| (v - m).exp()).sum::<f64>().ln();
            let best = a.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v)) - ln_s + log_1mh;
            let mut next = vec![(0u64, log_h, model.prior())];
            for ((l, _, s), ai) in plain.iter().zip(&a) {
                let v = ai - ln_s + log_1mh;
                if v >= log_prune || v == best {
                    let mut s = *s;
                    model.update(&mut s, x);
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
        assert!(d.begin.len() < 2 * d.support() + 64 + 1);
    }

    #[test]
    fn model_a_batch_paths_equal_the_scalar_ones() {
        let mut m = GaussianKnownVariance::new(0.5, 2.0, 0.7).unwrap();
        m.prepare(40);
        let mut r = rng::seeded(21);
        // Consecutive counts (the fast path) and counts with holes (the fallback).
        for counts in [
            (0..30).rev().collect::<Vec<usize>>(),
            vec![39, 30, 12, 11, 3, 0],
        ] {
            let stats: Vec<GaussianStats> = counts
                .iter()
                .map(|&n| GaussianStats {
                    mean: rng::gaussian(&mut r),
                    n,
                })
                .collect();
            let lp: Vec<f64> = stats.iter().map(|_| -rng::uniform(&mut r) * 20.0).collect();
            let x = rng::gaussian(&mut r);
            let mut out = vec![0.0; stats.len()];
            let max = m.joint_batch(&stats, &lp, x, &mut out);
            let want: Vec<f64> = stats
                .iter()
                .zip(&lp)
                .map(|(s, l)| l + m.log_predictive(s, x))
                .collect();
            assert_eq!(out, want);
            assert_eq!(max, want.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b)));
            let mut batch = stats.clone();
            m.update_batch(&mut batch, x);
            let mut one = stats.clone();
            for s in &mut one {
                m.update(s, x);
            }
            assert_eq!(batch, one);
            // The fused pass: same joint, same max, `next` = updated, input untouched.
            let before = stats.clone();
            let mut fused_out = vec![0.0; stats.len()];
            let mut next = vec![m.prior(); stats.len()];
            let fused_max = m.joint_update_batch(&stats, &lp, x, &mut fused_out, &mut next);
            assert_eq!(fused_out, want);
            assert_eq!(fused_max, max);
            assert_eq!(next, one);
            assert_eq!(stats, before);
        }
        assert_eq!(max4(&[]), f64::NEG_INFINITY);
        assert_eq!(max4(&[1.0, f64::NAN, 3.0, -1.0, 2.0, 5.0]), 5.0);
    }

    #[test]
    fn blocked_scans_equal_the_plain_ones() {
        let mut r = rng::seeded(5);
        for n in [0usize, 1, 3, 7, 8, 9, 16, 17, 31, 260] {
            // Few distinct values, so ties are common.
            let a: Vec<f64> = (0..n)
                .map(|_| (rng::uniform(&mut r) * 4.0).floor())
                .collect();
            for target in [0.0, 1.0, 3.0, 9.0] {
                let want = a.iter().rposition(|&v| v == target).unwrap_or(0);
                assert_eq!(last_index_of(&a, target), want, "n {n} target {target}");
            }
            let mut lp = vec![0.0; n];
            let count = grow_and_count(&mut lp, &a, 1.5, 0.0);
            let want: Vec<f64> = a.iter().map(|v| v - 1.5).collect();
            assert_eq!(lp, want);
            assert_eq!(count, want.iter().filter(|&&v| v < 0.0).count());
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
        let run = |d: &mut BocpdGaussian| -> Vec<u64> {
            xs.iter().map(|x| d.observe(*x).unwrap()).collect()
        };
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
}
