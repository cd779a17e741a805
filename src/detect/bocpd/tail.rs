//! The run lengths beyond the horizon, merged after each step into one tail
//! hypothesis whose mass is kept exactly and whose largest member competes
//! for the MAP (module docs of [`super`], "The tail beyond the horizon",
//! with the error bound); and the last-resort `max_support` guard, which
//! folds the longest runs into the longest kept one.

use super::model::ConjugateModel;
use super::posterior::Bocpd;

/// Bookkeeping of the merged tail (see [`Bocpd`]'s `tail`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct TailState {
    /// The step after which the merged run began (t − its count).
    pub(super) begin: u64,
    /// ln of the tail's summed probability when it was last folded.
    pub(super) log_mass: f64,
    /// ln probability of the tail's largest single run length.
    pub(super) member_lp: f64,
    /// The begin step of that run length.
    pub(super) member_begin: u64,
}

impl<M: ConjugateModel> Bocpd<M> {
    /// The merged tail, when there is one: (its run length as
    /// [`Bocpd::posterior`] reads it: the members' probability-weighted
    /// count, above the horizon, standing for every run length beyond it;
    /// ln of their summed probability).
    pub fn tail(&self) -> Option<(u64, f64)> {
        self.merged.and_then(|tl| {
            let i = self.tail_index()?;
            (self.begin[i] == tl.begin).then(|| (self.t - tl.begin, self.log_prob[i]))
        })
    }

    fn tail_index(&self) -> Option<usize> {
        (self.tail > self.head).then(|| self.tail - 1)
    }

    /// Merge every hypothesis whose run length exceeds the horizon into one,
    /// the tail, of run length horizon + 1 (module docs), and find the MAP
    /// again with the tail's largest member in place of its summed mass.
    pub(super) fn fold_tail(&mut self, horizon: u64) {
        let c = horizon.saturating_add(1);
        let t = self.t;
        // Run lengths increase along the window: the ones ≥ c are a suffix.
        let mut k = self.tail;
        while k > self.head + 1 && t - self.begin[k - 1] >= c {
            k -= 1;
        }
        if k == self.tail {
            self.merged = None;
            return;
        }
        let old = self.merged.take();
        let (best, max_lp) = self.largest_member(k, old);
        let count = self.merged_count(k, max_lp, c);
        let (mass, stats, count) = if self.tail - k == 1 {
            (self.log_prob[k], self.stats[k], t - self.begin[k])
        } else {
            let (mass, stats) = self.merge_members(k, max_lp, count);
            (mass, stats, count)
        };
        self.begin[k] = t - count;
        self.log_prob[k] = mass;
        self.stats[k] = stats;
        self.tail = k + 1;
        self.merged = Some(TailState {
            begin: t - count,
            log_mass: mass,
            member_lp: best.0,
            member_begin: best.1,
        });
        self.map_with_tail(k, best);
    }

    /// Over the members `k..tail` of the tail: the largest single run
    /// length (ln p, begin step; ties to the shortest run) and the largest
    /// ln p of a hypothesis. A member that is the previous tail stands for
    /// its own largest run, which moved by the same factor as its mass.
    fn largest_member(&self, k: usize, old: Option<TailState>) -> ((f64, u64), f64) {
        let mut best = (f64::NEG_INFINITY, 0u64);
        let mut max_lp = f64::NEG_INFINITY;
        for i in k..self.tail {
            let lp = self.log_prob[i];
            max_lp = max_lp.max(lp);
            let member = match old {
                // The previous tail: its members all moved by the same factor.
                Some(o) if self.begin[i] == o.begin => {
                    (o.member_lp + (lp - o.log_mass), o.member_begin)
                }
                _ => (lp, self.begin[i]),
            };
            if member.0 > best.0 || (member.0 == best.0 && member.1 > best.1) {
                best = member;
            }
        }
        (best, max_lp)
    }

    /// The merged count: the members' counts averaged with their masses
    /// (scaled by e^{−max_lp}), at least `c` = horizon + 1.
    fn merged_count(&self, k: usize, max_lp: f64, c: u64) -> u64 {
        let t = self.t;
        let (mut wn, mut ws) = (0.0, 0.0);
        for i in k..self.tail {
            let w = (self.log_prob[i] - max_lp).exp();
            wn += w * (t - self.begin[i]) as f64;
            ws += w;
        }
        if ws > 0.0 {
            ((wn / ws).round() as u64).max(c)
        } else {
            t - self.begin[k]
        }
    }

    /// The tail's ln mass (log-sum-exp of the members) and its statistic:
    /// [`ConjugateModel::merge`] folded over the members from the oldest,
    /// each pair rebuilt at `count`.
    fn merge_members(&self, k: usize, max_lp: f64, count: u64) -> (f64, M::Stats) {
        let t = self.t;
        let mut parts = [(self.model.prior(), 0u64, 0.0f64); 2];
        let mut sum = 0.0;
        let mut acc: Option<(M::Stats, f64)> = None;
        for i in (k..self.tail).rev() {
            let w = (self.log_prob[i] - max_lp).exp();
            sum += w;
            let n = t - self.begin[i];
            let (st, len) = match acc {
                None => {
                    parts[0] = (self.stats[i], n, w);
                    (self.model.merge(&parts[..1], count), w)
                }
                Some((st, wa)) => {
                    parts[0] = (st, count, wa);
                    parts[1] = (self.stats[i], n, w);
                    (self.model.merge(&parts, count), wa + w)
                }
            };
            acc = Some((st, len));
        }
        let stats = acc.map_or_else(|| self.model.prior(), |a| a.0);
        (max_lp + sum.ln(), stats)
    }

    /// The MAP among the exact runs `head..k` (ties to the shortest), then
    /// the tail's largest member `best` if it beats them.
    fn map_with_tail(&mut self, k: usize, best: (f64, u64)) {
        let mut bi = self.head;
        for i in self.head..k {
            if self.log_prob[i] > self.log_prob[bi] {
                bi = i;
            }
        }
        self.map_index = bi;
        if k == self.head || best.0 > self.log_prob[bi] {
            self.map_tail = Some(best);
        }
    }

    /// The last-resort guard: fold the longest runs into the longest kept one.
    pub(super) fn merge_tail(&mut self, cap: usize) {
        if self.support() <= cap {
            return;
        }
        // Entries head+cap−1 .. tail (the oldest) are merged into head+cap−1.
        let k = self.head + cap - 1;
        let merged = &self.log_prob[k..self.tail];
        let max = merged.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v));
        let sum: f64 = merged.iter().map(|v| (v - max).exp()).sum();
        self.log_prob[k] = max + sum.ln();
        self.tail = k + 1;
        // Recompute the MAP (merging may have changed it); ties to the shortest.
        let mut best = f64::NEG_INFINITY;
        for i in self.head..self.tail {
            if self.log_prob[i] > best {
                best = self.log_prob[i];
                self.map_index = i;
            }
        }
    }
}
