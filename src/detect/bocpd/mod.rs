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
//!
//! # The tail beyond the horizon (flat at any length)
//! Pruning alone does not bound the support on a long quiet stream: with
//! H = 10⁻³ the prior mass of run length l, H(1 − H)^l, stays above 10⁻¹⁰
//! up to l ≈ 23,000, and on a stationary stream (a hovering vehicle) the
//! likelihood does not cut it down: without a bound, support, buffers and
//! model A's constant table grow with the flight (≈ 100 bytes and ≈ 3.7 ns
//! per tick).
//! [`BocpdConfig::horizon`] (default [`DEFAULT_HORIZON`] = 1000) bounds it:
//! run lengths 0..=horizon are kept exactly; every longer one is merged,
//! after each step, into ONE tail hypothesis (support ≤ horizon + 2):
//!
//! - its probability is the sum of the merged ones (log-sum-exp): the mass
//!   of "the last change point is more than `horizon` steps ago" is kept
//!   exactly, never dropped;
//! - its statistic is [`ConjugateModel::merge`]: the members' per-observation
//!   moments (model A: the segment mean m; model B: m and the mean square)
//!   averaged with their probabilities, rebuilt at their probability-weighted
//!   count n_T (which keeps growing like a real run's; model A computes its
//!   constants directly instead of from the table);
//! - the MAP: every member of the tail is multiplied by the same predictive
//!   at each step, so the tail's largest single run length (its probability
//!   and begin step) is tracked exactly under the merge and competes for
//!   l̂_t with the exact runs (not the summed mass, which would make "≥ H"
//!   the MAP spuriously). Ties still go to the shortest run.
//!
//! **Error bound.** Adams & MacKay's recursion (their eq 3) uses, for each
//! run, the predictive π_l = p(x_t | x_t^(l)). The merge replaces the tail's
//! mixture f(x) = Σ_l w_l N(x; μ_l, v_l) (w the members' normalised weights,
//! v_l = σ² + σ_l², σ_l² = (1/σ0² + l/σ²)⁻¹ < σ²/l, the predictive of their
//! eq 18 for model A) by one Gaussian q(x) = N(x; μ̄, v̄) with μ̄ = Σ w_l μ_l.
//! With z = |x − μ̄|/σ and δ = max_l |μ_l − μ̄|/σ, for l ≥ horizon = L:
//!
//! ```text
//! |ln v_l − ln v̄| ≤ ln(1 + 1/L) ≤ 1/L,   |1/v_l − 1/v̄| ≤ 1/(L σ²)
//! −δ²/2 ≤ ln( Σ w_l N(x; μ_l, v̄) / N(x; μ̄, v̄) ) ≤ z² δ²/2
//!         (Jensen below; Hoeffding's lemma above, since Σ w_l (μ_l − μ̄) = 0)
//! ⇒ |ln f(x) − ln q(x)| ≤ (1 + z²)(1/(2L) + δ²/2)  per step,
//! ```
//!
//! second order in the members' spread because the merged mean is their
//! weighted mean (the first-order term cancels). On a stationary segment the
//! means of runs of length ≥ L differ by O(1/√L) in σ units, so the per-step
//! error in the tail's likelihood is O(1/L) ≈ 10⁻³ (1 + z²) at the default;
//! the exact runs (l ≤ L) are untouched, and their relative probabilities
//! move only through the evidence the tail contributes. The error is a
//! per-step bound on the tail's likelihood: it compounds only while the tail
//! carries the mass, and is tested, not just bounded: against the exact
//! posterior (no horizon, no pruning) on 6000-step seeded streams with a
//! change after 4000 steps, the total variation of the run-length
//! distribution coarsened to {0, …, L, > L} stays ≤ 3.0·10⁻² (H = 10⁻³) and
//! ≤ 7.1·10⁻³ (H = 10⁻²); the MAP run length and the alarms are identical at
//! every step at H = 10⁻³, and at H = 10⁻² differ in 10 (3) of 6000 steps,
//! all near-ties (the exact probabilities of the two run lengths within 4 %).
//! Model B (Student-t) the same: 3.2·10⁻³, identical MAP and alarms.
//!
//! Why 1000: twice the longest evaluation flight (≤ 500 ticks: no evaluation
//! or cross-check stream reaches it, so the horizon never changes their
//! results), 100 × τ and 20 × the warm-up in use, v within 0.1 % of σ², and
//! ≈ 3.7 µs per step at 3.7 ns per hypothesis.
//!
//! # Code
//! - `model`: the [`ConjugateModel`] trait and its scalar batch pass;
//! - `gaussian`: model A, [`GaussianKnownVariance`] (eq 17–18);
//! - `normal_gamma`: model B, [`NormalGamma`] (Student-t predictive);
//! - `posterior`: [`Bocpd`], the run-length recursion (eq 16, 19) in log
//!   space and the pruning;
//! - `tail`: the merged tail beyond the horizon and the `max_support` guard;
//! - `detector`: the alarm rule and the [`Detector`](super::Detector)
//!   implementation.

mod detector;
mod gaussian;
mod model;
mod normal_gamma;
mod posterior;
mod tail;

#[cfg(test)]
mod tests;

pub use gaussian::{GaussianKnownVariance, GaussianStats};
pub use model::ConjugateModel;
pub use normal_gamma::{NormalGamma, NormalGammaStats};
pub use posterior::Bocpd;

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
    /// Run lengths up to this are kept exactly; longer ones are merged into
    /// one tail hypothesis (module docs, "The tail beyond the horizon").
    /// Default [`DEFAULT_HORIZON`]; `None` keeps every run length apart.
    pub horizon: Option<u64>,
}

/// The default [`BocpdConfig::horizon`]: 1000 run lengths. Twice the longest
/// evaluation flight (≤ 500 ticks, which therefore never reach it), 100 × the
/// τ and 20 × the warm-up in use; at n ≥ 1000 model A's predictive variance is
/// within a factor 1 + 1/1000 of σ² (module docs for the error bound).
pub const DEFAULT_HORIZON: u64 = 1000;

impl Default for BocpdConfig {
    fn default() -> Self {
        Self {
            hazard: 0.01,
            tau: 10,
            warmup: 50,
            prune: 1e-10,
            max_support: None,
            horizon: Some(DEFAULT_HORIZON),
        }
    }
}

/// The known-variance BOCPD of the paper.
pub type BocpdGaussian = Bocpd<GaussianKnownVariance>;
/// The Student-t BOCPD.
pub type BocpdStudent = Bocpd<NormalGamma>;
