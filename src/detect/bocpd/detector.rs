//! The alarm rule of BOCPD (the paper's: the most probable run length
//! l̂_t is at most τ, once more than `warmup` observations have been seen)
//! and [`Bocpd`] behind the [`Detector`] trait.

use super::model::ConjugateModel;
use super::posterior::Bocpd;
use crate::detect::{Detector, Diagnostics, Sample, SkipReason, Verdict};

impl<M: ConjugateModel> Bocpd<M> {
    /// The verdict on the state after a step: alarm when t > w and l̂_t ≤ τ.
    pub(super) fn verdict(&self) -> Verdict {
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
        self.restart();
    }

    fn name(&self) -> &'static str {
        "bocpd"
    }
}
