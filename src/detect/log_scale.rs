//! A detector watching ln(x + offset) instead of x: a statistic whose spread grows
//! with its level (a normalised residual on a vehicle whose noise model is too
//! tight or too loose for a flight) has a spread about its own level that is
//! nearly the same on every flight once taken in logarithms, so one observation
//! variance serves flights whose levels differ tenfold. A non-finite value, or one
//! with x + offset ≤ 0, reaches the inner detector as NaN (skipped).

use super::{Detector, Sample, Verdict};

/// See the module doc.
#[derive(Debug)]
pub struct LogScale<D> {
    inner: D,
    offset: f64,
}

impl<D: Detector> LogScale<D> {
    /// `inner` on ln(x + `offset`).
    pub fn new(inner: D, offset: f64) -> Self {
        Self { inner, offset }
    }
}

impl<D: Detector> Detector for LogScale<D> {
    fn update(&mut self, sample: &Sample) -> Verdict {
        let y = sample.value + self.offset;
        let value = if y > 0.0 && y.is_finite() {
            y.ln()
        } else {
            f64::NAN
        };
        self.inner.update(&Sample { value, ..*sample })
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    fn name(&self) -> &'static str {
        self.inner.name()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::{Bocpd, GaussianKnownVariance};

    #[test]
    fn a_tenfold_level_is_learnt_and_a_step_in_it_alarms() {
        let cfg = crate::detect::bocpd::BocpdConfig {
            warmup: 20,
            ..crate::detect::bocpd::BocpdConfig::default()
        };
        // A flight whose statistic sits at 10 ± 20 %: in logs a level of ln(10.5)
        // with a spread of ≈ 0.2, learnt by the run's mean.
        let build = || {
            LogScale::new(
                Bocpd::new(GaussianKnownVariance::new(0.5, 16.0, 0.04).unwrap(), cfg).unwrap(),
                0.5,
            )
        };
        let mut d = build();
        let wobble = |i: usize| 1.0 + 0.2 * ((i as f64) * 1.7).sin();
        assert!((0..300).all(|i| !d.update(&Sample::scalar(10.0 * wobble(i))).alarm));
        let mut d = build();
        for i in 0..100 {
            d.update(&Sample::scalar(10.0 * wobble(i)));
        }
        assert!((100..130).any(|i| d.update(&Sample::scalar(40.0 * wobble(i))).alarm));
        let v = d.update(&Sample::scalar(-1.0));
        assert!(v.skipped.is_some(), "{v:?}");
    }
}
