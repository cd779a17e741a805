//! The conjugate observation model behind BOCPD: per-run sufficient
//! statistics, the predictive log-density of the next value (the paper's
//! eq 18) and the update by one value (eq 17), plus the one-run-at-a-time
//! batch pass every model may fall back on.

/// A conjugate observation model: per-run sufficient statistics, the
/// predictive log-density of the next value, and the update by one value.
///
/// Every method is also given `n`, the number of values the run holds (its
/// run length), so a model whose predictive depends on n only through
/// constants (model A) need not store it per run.
pub trait ConjugateModel: Clone {
    /// Sufficient statistics of one run (plus cached predictive constants).
    type Stats: Copy + std::fmt::Debug + PartialEq;
    /// The statistics of an empty run (the prior).
    fn prior(&self) -> Self::Stats;
    /// Called once per step, before any predictive, with the longest run
    /// length alive: lets a model extend constants it caches per run length.
    fn prepare(&mut self, _longest_run: u64) {}
    /// ln p(x | the run's statistics), the run holding `n` values.
    fn log_predictive(&self, stats: &Self::Stats, n: u64, x: f64) -> f64;
    /// Add x to a run holding `n` values.
    fn update(&self, stats: &mut Self::Stats, n: u64, x: f64);
    /// The tail merge (see the module docs): one statistic for a run of `n`
    /// values standing for the weighted mixture of `parts`, each (statistics,
    /// its count, its weight ≥ 0; the weights need not sum to one). The
    /// per-observation moments of the parts (mean, and for models that
    /// learn the variance, mean square) are averaged with the weights and
    /// the statistic rebuilt at count `n`.
    fn merge(&self, parts: &[(Self::Stats, u64, f64)], n: u64) -> Self::Stats;
    /// For every run i (newest first; run i holds `t − begin[i]` values,
    /// strictly increasing along the slice): `out[i] = lp[i] +
    /// log_predictive(stats[i], n_i, x)` and `next[i]` = `stats[i]` after
    /// absorbing x, leaving `stats` as it was (so a step that is refused
    /// changes nothing). Returns the max of `out` (−∞ when empty; NaNs
    /// ignored). All slices have the same length. Models override it to do
    /// it in one vectorised pass; the results must equal this default's.
    #[allow(clippy::too_many_arguments)]
    fn joint_update_batch(
        &self,
        stats: &[Self::Stats],
        t: u64,
        begin: &[u64],
        lp: &[f64],
        x: f64,
        out: &mut [f64],
        next: &mut [Self::Stats],
    ) -> f64 {
        scalar_joint_update(self, stats, t, begin, lp, x, out, next)
    }
}

/// The default [`ConjugateModel::joint_update_batch`], callable by models
/// that override it for their fast path.
#[allow(clippy::too_many_arguments)]
pub(super) fn scalar_joint_update<M: ConjugateModel>(
    model: &M,
    stats: &[M::Stats],
    t: u64,
    begin: &[u64],
    lp: &[f64],
    x: f64,
    out: &mut [f64],
    next: &mut [M::Stats],
) -> f64 {
    let mut max = f64::NEG_INFINITY;
    let runs = stats.iter().zip(begin).zip(lp);
    for (((s, b), l), (a, nx)) in runs.zip(out.iter_mut().zip(next.iter_mut())) {
        let n = t - b;
        *a = l + model.log_predictive(s, n, x);
        *nx = *s;
        model.update(nx, n, x);
        max = if *a > max { *a } else { max };
    }
    max
}
