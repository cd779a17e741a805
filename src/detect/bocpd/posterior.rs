//! The run-length posterior of BOCPD (eq 16 and 19) in log space: the
//! joint of each run with the new value, its normaliser, the growth and
//! change-point probabilities, and the pruning of runs below `prune`
//! (module docs of [`super`]). The hypotheses live in a window of reused
//! buffers; after the support has reached its largest size, a step
//! allocates nothing.

use super::BocpdConfig;
use super::model::{ConjugateModel, scalar_joint_update};
use super::tail::TailState;
use crate::detect::fastmath::sum_exp_below;
use crate::detect::{DetectError, check_param};

/// One pass after the normaliser is known: `lp[i] = a[i] − shift` for all i
/// (equal lengths). Returns how many of the results are below `log_prune`
/// and the first index i with `a[i] == target` (0 when there is none). Four
/// lanes and no branch per element, so it vectorises.
pub(super) fn grow_count_find(
    lp: &mut [f64],
    a: &[f64],
    shift: f64,
    log_prune: f64,
    target: f64,
) -> (usize, usize) {
    let mut count = [0u64; 4];
    let mut first = None;
    let (lp4, lp_rest) = lp.as_chunks_mut::<4>();
    let (a4, a_rest) = a.as_chunks::<4>();
    for (k, (l, v)) in lp4.iter_mut().zip(a4).enumerate() {
        let mut hit = false;
        for ((lj, vj), cj) in l.iter_mut().zip(v).zip(count.iter_mut()) {
            *lj = vj - shift;
            *cj += u64::from(*lj < log_prune);
            hit |= *vj == target;
        }
        if hit && first.is_none() {
            first = Some(4 * k);
        }
    }
    let mut total = count.iter().sum::<u64>();
    let base = 4 * a4.len();
    for (i, (l, v)) in lp_rest.iter_mut().zip(a_rest).enumerate() {
        *l = v - shift;
        total += u64::from(*l < log_prune);
        if *v == target && first.is_none() {
            first = Some(base + i);
        }
    }
    let first = first.map_or(0, |f| {
        f + a[f..].iter().position(|&v| v == target).unwrap_or(0)
    });
    (usize::try_from(total).unwrap_or(usize::MAX), first)
}

/// The BOCPD detector over a conjugate model `M`.
///
/// Hypotheses are stored newest first (shortest run first) in the window
/// `head..tail` of equally long buffers with free room before `head`: the
/// new run of each step is written at `head − 1`, old runs dying after a
/// change are dropped by moving `tail`, and each hypothesis remembers the
/// step at which its run began, so growing every run by one costs nothing.
/// When `head` reaches 0 the window is moved to the end of the buffers
/// (grown first if it would fill more than half of them): an O(support)
/// copy at most once per support-many steps.
#[derive(Debug, Clone)]
pub struct Bocpd<M: ConjugateModel> {
    /// The observation model (and the constants it caches).
    pub(super) model: M,
    /// The settings, as validated by [`Bocpd::new`].
    pub(super) cfg: BocpdConfig,
    /// ln H.
    pub(super) log_h: f64,
    /// ln(1 − H).
    pub(super) log_1mh: f64,
    /// ln of the pruning threshold (−∞ when pruning is off).
    pub(super) log_prune: f64,
    /// Observations consumed, t.
    pub(super) t: u64,
    /// For each hypothesis, the step after which its run began: run length = t − begin.
    pub(super) begin: Vec<u64>,
    /// ln P(l_t = t − begin[i] | x_1:t).
    pub(super) log_prob: Vec<f64>,
    /// For each hypothesis, its run's sufficient statistics.
    pub(super) stats: Vec<M::Stats>,
    /// Double buffer for `stats`: the fused pass writes the updated
    /// statistics here; swapped in once the step is accepted.
    pub(super) stats_next: Vec<M::Stats>,
    /// Scratch: the joint a_l of the step being computed.
    pub(super) scratch: Vec<f64>,
    /// The live window is `head..tail` in every buffer: its first index.
    pub(super) head: usize,
    /// One past the live window's last index.
    pub(super) tail: usize,
    /// Index (into the buffers) of the MAP hypothesis.
    pub(super) map_index: usize,
    /// While the tail exists (the oldest hypothesis, count horizon + 1): its
    /// begin step, ln of its mass when last folded, and its largest single
    /// run length's (ln probability, begin step).
    pub(super) merged: Option<TailState>,
    /// The MAP is the tail's largest member: (ln probability, begin step).
    pub(super) map_tail: Option<(f64, u64)>,
}

/// Buffer length of a fresh detector.
pub(super) const INITIAL_ROOM: usize = 64;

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
        if let Some(hz) = cfg.horizon {
            check_param("horizon", hz as f64, hz >= 1, "must be at least 1")?;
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
            tail: 0,
            map_index: 0,
            merged: None,
            map_tail: None,
        };
        d.restart();
        Ok(d)
    }

    /// Back to the initial state P(l_0 = 0) = 1 with the buffers at their
    /// initial length (what [`Bocpd::new`] builds).
    pub(super) fn restart(&mut self) {
        let prior = self.model.prior();
        self.t = 0;
        self.begin.clear();
        self.log_prob.clear();
        self.stats.clear();
        self.stats_next.clear();
        self.scratch.clear();
        self.begin.resize(INITIAL_ROOM, 0);
        self.log_prob.resize(INITIAL_ROOM, f64::NEG_INFINITY);
        self.stats.resize(INITIAL_ROOM, prior);
        self.stats_next.resize(INITIAL_ROOM, prior);
        self.scratch.resize(INITIAL_ROOM, 0.0);
        self.tail = INITIAL_ROOM;
        self.head = INITIAL_ROOM - 1;
        self.begin[self.head] = 0;
        self.log_prob[self.head] = 0.0;
        self.map_index = self.head;
        self.merged = None;
        self.map_tail = None;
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
        self.tail - self.head
    }

    /// The most probable run length l̂_t (ties to the shortest).
    pub fn map_run_length(&self) -> u64 {
        if let Some((_, b)) = self.map_tail {
            return self.t - b;
        }
        self.begin.get(self.map_index).map_or(0, |b| self.t - b)
    }

    /// The posterior probability of l̂_t.
    pub fn map_prob(&self) -> f64 {
        if let Some((lp, _)) = self.map_tail {
            return lp.exp();
        }
        self.log_prob.get(self.map_index).map_or(1.0, |l| l.exp())
    }

    /// The kept posterior as (run length, ln probability), shortest run first.
    pub fn posterior(&self) -> impl Iterator<Item = (u64, f64)> + '_ {
        let (h, e) = (self.head, self.tail);
        self.begin[h..e]
            .iter()
            .zip(self.log_prob[h..e].iter())
            .map(|(b, lp)| (self.t - b, *lp))
    }

    /// Consume one value and return l̂_t. A non-finite `x` is ignored
    /// (state unchanged) and `None` returned; so is an `x` to which every
    /// hypothesis gives zero density.
    pub fn observe(&mut self, x: f64) -> Option<u64> {
        if !x.is_finite() {
            return None;
        }
        let max = self.joint(x);
        // Pass 2: ln S = logsumexp a_l (the max term is e^0 = 1, so sum ≥ 1).
        let sum = sum_exp_below(&self.scratch[self.head..self.tail], max);
        if !(max.is_finite() && sum.is_finite() && sum >= 1.0) {
            // Every hypothesis gives x zero density, or a NaN crept in:
            // nothing sensible to learn from x, keep the state as it is.
            return None;
        }
        // Accepted: the runs' statistics now include x (eq 17).
        std::mem::swap(&mut self.stats, &mut self.stats_next);
        let shift = max + sum.ln() - self.log_1mh;
        let (best, map) = self.grow_and_prune(shift, max);
        self.t += 1;
        self.push_new_run(best, map);
        if let Some(hz) = self.cfg.horizon {
            self.fold_tail(hz);
        }
        if let Some(cap) = self.cfg.max_support {
            self.merge_tail(cap);
        }
        Some(self.map_run_length())
    }

    /// Pass 1: the joint a_l = ln P(l_{t−1} = l) + ln p(x | run l) of every
    /// hypothesis into `scratch`, and its max. The runs' updated statistics
    /// (eq 17) go to `stats_next` in the same pass; `stats` is untouched.
    fn joint(&mut self, x: f64) -> f64 {
        let (h, e) = (self.head, self.tail);
        // The merged tail (its count is not consecutive to the exact runs'),
        // when there is one, is the last hypothesis and takes the scalar path.
        let x_end = if self.tail().is_some() { e - 1 } else { e };
        let longest = self
            .begin
            .get(x_end.wrapping_sub(1))
            .map_or(0, |b| self.t - b);
        self.model.prepare(longest);
        let model = &self.model;
        let log_prob = &self.log_prob[h..e];
        let scratch = &mut self.scratch[h..e];
        let begin = &self.begin[h..e];
        let m = x_end - h;
        let mut max = model.joint_update_batch(
            &self.stats[h..x_end],
            self.t,
            &begin[..m],
            &log_prob[..m],
            x,
            &mut scratch[..m],
            &mut self.stats_next[h..x_end],
        );
        if x_end < e {
            let tail_max = scalar_joint_update(
                model,
                &self.stats[x_end..e],
                self.t,
                &begin[m..],
                &log_prob[m..],
                x,
                &mut scratch[m..],
                &mut self.stats_next[x_end..e],
            );
            max = if tail_max > max { tail_max } else { max };
        }
        max
    }

    /// Pass 3: growth probabilities ln P(l_t = l + 1) = a_l − shift (eq 19)
    /// into `log_prob`, then the pruning: every run below `log_prune` is
    /// dropped except the MAP, the run where a_l = max (the newest such run
    /// on ties). Returns the MAP's ln probability and its index relative to
    /// `head` after the pruning.
    fn grow_and_prune(&mut self, shift: f64, max: f64) -> (f64, usize) {
        let (h, e) = (self.head, self.tail);
        let n = e - h;
        let log_prune = self.log_prune;
        let log_prob = &mut self.log_prob[h..e];
        let (mut prunable, best_i) =
            grow_count_find(log_prob, &self.scratch[h..e], shift, log_prune, max);
        let best = log_prob.get(best_i).copied().unwrap_or(f64::NEG_INFINITY);
        // The MAP hypothesis is never pruned.
        if best < log_prune {
            prunable -= 1;
        }
        // The common case: only the oldest runs die (a suffix).
        let mut keep = n;
        while keep > best_i + 1 && log_prob[keep - 1] < log_prune {
            keep -= 1;
        }
        if n - keep == prunable {
            self.tail = h + keep;
            (best, best_i)
        } else {
            (best, self.compact(best_i))
        }
    }

    /// The general pruning: move the live entries (at or above `log_prune`,
    /// and the MAP at `head + best_i`) towards `head`, in order. Returns the
    /// MAP's new index relative to `head`.
    fn compact(&mut self, best_i: usize) -> usize {
        let (h, e) = (self.head, self.tail);
        let mut map = best_i;
        let mut w = h;
        for i in h..e {
            if self.log_prob[i] >= self.log_prune || i == h + best_i {
                if i == h + best_i {
                    map = w - h;
                }
                self.begin[w] = self.begin[i];
                self.log_prob[w] = self.log_prob[i];
                self.stats[w] = self.stats[i];
                w += 1;
            }
        }
        self.tail = w;
        map
    }

    /// The new run of step t: probability H, the prior's statistics, at
    /// `head − 1`; then the MAP between it and the grown run `map` (relative
    /// to the old `head`, ln probability `best`), ties to the new run.
    fn push_new_run(&mut self, best: f64, map: usize) {
        if self.head == 0 {
            self.make_room();
        }
        self.head -= 1;
        let h = self.head;
        self.begin[h] = self.t;
        self.log_prob[h] = self.log_h;
        self.stats[h] = self.model.prior();
        self.map_index = if self.log_h >= best { h } else { h + 1 + map };
        self.map_tail = None;
    }

    /// Move the live window to the end of the buffers, growing them first
    /// so that at least as much room as the window is left in front of it.
    /// The caller sets `map_index` afterwards (its only caller,
    /// `push_new_run`, recomputes it right after).
    fn make_room(&mut self) {
        let len = self.tail - self.head;
        let want = 2 * len + INITIAL_ROOM;
        if self.begin.len() < want {
            let prior = self.model.prior();
            self.begin.resize(want, 0);
            self.log_prob.resize(want, f64::NEG_INFINITY);
            self.stats.resize(want, prior);
            self.stats_next.resize(want, prior);
            self.scratch.resize(want, 0.0);
        }
        let to = self.begin.len() - len;
        let from = self.head..self.tail;
        self.begin.copy_within(from.clone(), to);
        self.log_prob.copy_within(from.clone(), to);
        self.stats.copy_within(from, to);
        self.head = to;
        self.tail = to + len;
    }
}
