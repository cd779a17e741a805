//! A one-sided alarm for a change detector on a statistic that an attack can only
//! raise (beyond the paper; `ins`).
//!
//! BOCPD flags a change of the mean in either direction: its alarm is a short MAP
//! run length, whatever the new segment's level. The `ins` statistic (the RMS
//! normalised residual of the GNSS fix against an unaided inertial shadow) grows
//! under every drag, in any direction; a *fall* means GNSS and the inertial
//! reference agree better than before, which no spoofer causes. Measured on
//! nominal hovers (`rehearse --mode watch`, seeds 5001–5020, not test seeds): the
//! statistic of the first generation of shadows sat at ≈ 2.0–2.3, fell to ≈ 1.0
//! when they were replaced at ≈ 46 s, and BOCPD alarmed on the fall in 2 of 20
//! hovers (run length 7–8 at 47.4 s and 47.6 s). The evaluation's missions (≈ 45 s)
//! never reach a second shadow generation, so its calibration never saw one.
//!
//! [`Rising`] passes the inner detector's verdict through, but an alarm only
//! while the mean of the values since the inner detector's change point (the MAP
//! run, at most the window of the latest values, τ + 1) is above both `level`
//! (the nominal mean μ0) and the mean of the (up to `window`) values just before
//! the run: a change down — even one that stays above the nominal level, like a
//! fall from 3 to 1.7 — or a change that stays below the nominal level is not an
//! alarm. The inner detector's state and diagnostics are untouched, so the change
//! point it dates (the rollback's) is the same.

use std::collections::VecDeque;

use super::{Detector, Diagnostics, Sample, Verdict};

/// The window for an inner BOCPD alarming at MAP run length ≤ `tau`: its longest
/// alarming run, τ + 1 values.
pub fn window_for_tau(tau: u64) -> usize {
    usize::try_from(tau)
        .unwrap_or(usize::MAX - 1)
        .saturating_add(1)
}

/// See the module doc.
#[derive(Debug)]
pub struct Rising<D> {
    inner: D,
    level: f64,
    recent: VecDeque<f64>,
    window: usize,
}

impl<D: Detector> Rising<D> {
    /// `inner`, alarming only while the mean of the latest values of its MAP run
    /// (at most `window`, ≥ 1) is above `level`.
    pub fn new(inner: D, level: f64, window: usize) -> Self {
        let window = window.max(1);
        Self {
            inner,
            level,
            recent: VecDeque::with_capacity(2 * window),
            window,
        }
    }
}

impl<D: Detector> Detector for Rising<D> {
    fn update(&mut self, sample: &Sample) -> Verdict {
        let mut v = self.inner.update(sample);
        if v.skipped.is_some() {
            return v;
        }
        if self.recent.len() == 2 * self.window {
            self.recent.pop_front();
        }
        self.recent.push_back(sample.value);
        if v.alarm {
            // The run since the change point; the latest value at least.
            let run = match v.diagnostics {
                Diagnostics::Bocpd { map_run_length, .. } => {
                    usize::try_from(map_run_length).unwrap_or(usize::MAX)
                }
                _ => self.window,
            }
            .clamp(1, self.window.min(self.recent.len()));
            // Newest first: the run, then up to `window` values before it.
            let newest = self.recent.iter().rev();
            let run_mean = newest.clone().take(run).sum::<f64>() / run as f64;
            let before = (self.recent.len() - run).min(self.window);
            let risen = before == 0
                || run_mean > newest.skip(run).take(before).sum::<f64>() / before as f64;
            v.alarm = run_mean > self.level && risen;
        }
        v
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.recent.clear();
    }

    fn name(&self) -> &'static str {
        self.inner.name()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::detect::bocpd::{Bocpd, BocpdConfig, GaussianKnownVariance};

    fn bocpd() -> Bocpd<GaussianKnownVariance> {
        Bocpd::new(
            GaussianKnownVariance::new(1.5, 0.25, 0.05).unwrap(),
            BocpdConfig {
                hazard: 0.01,
                tau: 10,
                warmup: 20,
                ..BocpdConfig::default()
            },
        )
        .unwrap()
    }

    /// First alarm of `d` on 100 values at `before`, then `after`.
    fn first_alarm(d: &mut impl Detector, before: f64, after: f64) -> Option<usize> {
        (0..200).find(|&t| {
            let x = if t < 100 { before } else { after };
            d.update(&Sample::scalar(x)).alarm
        })
    }

    #[test]
    fn a_rise_alarms_as_the_inner_detector_does() {
        let plain = first_alarm(&mut bocpd(), 1.5, 3.0);
        let rising = first_alarm(&mut Rising::new(bocpd(), 1.5, 11), 1.5, 3.0);
        assert!(plain.is_some_and(|t| t >= 100), "{plain:?}");
        assert_eq!(rising, plain);
    }

    /// BOCPD alarms on the change from `before` to `after` (the control) and
    /// `Rising` does not.
    fn suppressed(before: f64, after: f64) {
        let plain = first_alarm(&mut bocpd(), before, after);
        assert!(plain.is_some_and(|t| t >= 100), "the control: {plain:?}");
        assert_eq!(
            first_alarm(&mut Rising::new(bocpd(), 1.5, 11), before, after),
            None
        );
    }

    #[test]
    fn a_fall_does_not_alarm_though_the_inner_detector_does() {
        suppressed(2.2, 1.0);
    }

    #[test]
    fn a_fall_that_stays_above_the_level_does_not_alarm() {
        suppressed(3.0, 1.8);
    }

    #[test]
    fn skipped_values_are_not_averaged_and_reset_forgets() {
        let mut d = Rising::new(bocpd(), 1.5, 11);
        assert!(d.update(&Sample::scalar(f64::NAN)).skipped.is_some());
        assert!(d.recent.is_empty());
        d.update(&Sample::scalar(2.0));
        d.reset();
        assert!(d.recent.is_empty());
        assert_eq!(
            first_alarm(&mut d, 1.5, 3.0),
            first_alarm(&mut bocpd(), 1.5, 3.0)
        );
    }
}
