//! The Page-Hinkley test (Page 1954), reproducing the behaviour of River
//! 0.26's `drift.PageHinkley` step for step, so that alarms agree exactly
//! (the cross-check script compares them).
//!
//! State after each value x_t (n = values since the last reset):
//!
//! ```text
//! x̄_n   = x̄_{n−1} + (1/n)(x_t − x̄_{n−1})          (running mean, the new value included)
//! d_t   = x_t − x̄_n
//! m_t   = α m_{t−1} + d_t − δ                    (upward cumulative sum, m_0 = 0)
//! M_t   = α M_{t−1} + d_t + δ                    (downward cumulative sum, M_0 = 0)
//! m_min = min(m_min, m_t)                        (starts at +∞)
//! M_max = max(M_max, M_t)                        (starts at −1, as River does)
//! test_increase = m_t − m_min,  test_decrease = M_max − M_t
//! ```
//!
//! Once n ≥ `min_instances`, a drift is detected when the statistic of the
//! chosen mode exceeds `threshold` (λ) strictly: up → test_increase, down →
//! test_decrease, both → either. Reset semantics are River's: the detection
//! is reported on the value that caused it, and the state is reset at the
//! start of the *next* update (so the value after a detection starts a fresh
//! mean with n = 1).
//!
//! River defaults: min_instances = 30, δ = 0.005, λ = 50, α = 1 − 1e-4,
//! mode both.

use super::{DetectError, Detector, Diagnostics, Sample, SkipReason, Verdict, check_param};

/// Which direction of change the test watches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PhMode {
    /// Increases of the mean.
    Up,
    /// Decreases of the mean.
    Down,
    /// Both directions.
    Both,
}

/// Page-Hinkley parameters (River's names).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PageHinkleyConfig {
    /// Minimum number of values (since the last reset) before a detection.
    pub min_instances: u64,
    /// Magnitude of changes tolerated, δ.
    pub delta: f64,
    /// Detection threshold, λ.
    pub threshold: f64,
    /// Forgetting factor of the cumulative sums, α.
    pub alpha: f64,
    /// Direction(s) watched.
    pub mode: PhMode,
}

impl Default for PageHinkleyConfig {
    fn default() -> Self {
        Self {
            min_instances: 30,
            delta: 0.005,
            threshold: 50.0,
            alpha: 1.0 - 0.0001,
            mode: PhMode::Both,
        }
    }
}

/// The Page-Hinkley detector.
#[derive(Debug, Clone)]
pub struct PageHinkley {
    cfg: PageHinkleyConfig,
    n: f64,
    mean: f64,
    sum_increase: f64,
    sum_decrease: f64,
    min_increase: f64,
    max_decrease: f64,
    drift_detected: bool,
}

impl PageHinkley {
    /// Build the detector.
    ///
    /// # Errors
    /// `delta`, `threshold` or `alpha` not finite (River accepts any finite
    /// value; so does this).
    pub fn new(cfg: PageHinkleyConfig) -> Result<Self, DetectError> {
        check_param("delta", cfg.delta, cfg.delta.is_finite(), "must be finite")?;
        check_param(
            "threshold",
            cfg.threshold,
            cfg.threshold.is_finite(),
            "must be finite",
        )?;
        check_param("alpha", cfg.alpha, cfg.alpha.is_finite(), "must be finite")?;
        let mut d = Self {
            cfg,
            n: 0.0,
            mean: 0.0,
            sum_increase: 0.0,
            sum_decrease: 0.0,
            min_increase: f64::INFINITY,
            max_decrease: -1.0,
            drift_detected: false,
        };
        d.reset();
        Ok(d)
    }

    /// The settings.
    pub fn config(&self) -> &PageHinkleyConfig {
        &self.cfg
    }

    /// Consume one value; `Some(drift detected)`, or `None` for a non-finite
    /// value (ignored, state unchanged).
    pub fn observe(&mut self, x: f64) -> Option<bool> {
        if !x.is_finite() {
            return None;
        }
        if self.drift_detected {
            self.reset();
        }
        // River's stats.Mean: n += w; mean += (w / n) * (x − mean), w = 1.
        self.n += 1.0;
        self.mean += (1.0 / self.n) * (x - self.mean);
        let dev = x - self.mean;
        self.sum_increase = self.cfg.alpha * self.sum_increase + dev - self.cfg.delta;
        self.sum_decrease = self.cfg.alpha * self.sum_decrease + dev + self.cfg.delta;
        if self.sum_increase < self.min_increase {
            self.min_increase = self.sum_increase;
        }
        if self.sum_decrease > self.max_decrease {
            self.max_decrease = self.sum_decrease;
        }
        if self.n >= self.cfg.min_instances as f64 {
            let (up, down) = self.tests();
            self.drift_detected = match self.cfg.mode {
                PhMode::Up => up > self.cfg.threshold,
                PhMode::Down => down > self.cfg.threshold,
                PhMode::Both => up > self.cfg.threshold || down > self.cfg.threshold,
            };
        }
        Some(self.drift_detected)
    }

    /// (test_increase, test_decrease) as of the last value.
    pub fn tests(&self) -> (f64, f64) {
        (
            self.sum_increase - self.min_increase,
            self.max_decrease - self.sum_decrease,
        )
    }
}

impl Detector for PageHinkley {
    fn update(&mut self, sample: &Sample) -> Verdict {
        match self.observe(sample.value) {
            None => Verdict::skipped(SkipReason::NonFinite),
            Some(alarm) => {
                let (test_increase, test_decrease) = self.tests();
                Verdict {
                    alarm,
                    skipped: None,
                    diagnostics: Diagnostics::PageHinkley {
                        test_increase,
                        test_decrease,
                        mean: self.mean,
                    },
                }
            }
        }
    }

    fn reset(&mut self) {
        self.n = 0.0;
        self.mean = 0.0;
        self.sum_increase = 0.0;
        self.sum_decrease = 0.0;
        self.min_increase = f64::INFINITY;
        self.max_decrease = -1.0;
        self.drift_detected = false;
    }

    fn name(&self) -> &'static str {
        "page-hinkley"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// River's own doctest: rng.choices([0, 1], k=1000) + rng.choices(range(4, 8), k=1000)
    /// with Python's random.Random(12345) detects at index 1006 (0-based). We
    /// cannot reproduce Python's Mersenne Twister here, so this checks the
    /// same shape: a step from a {0,1} stream to a {4..7} stream is found a
    /// few values after the step, and not before.
    #[test]
    fn finds_a_step_soon_after_it_and_not_before() {
        let mut d = PageHinkley::new(PageHinkleyConfig::default()).unwrap();
        let mut first = None;
        for i in 0..2000u64 {
            // Deterministic stand-in for the doctest's stream.
            let x = if i < 1000 {
                (i * 7 % 2) as f64
            } else {
                4.0 + (i * 5 % 4) as f64
            };
            if d.observe(x).unwrap() && first.is_none() {
                first = Some(i);
            }
        }
        let first = first.unwrap();
        assert!((1000..1020).contains(&first), "{first}");
    }

    #[test]
    fn reset_happens_on_the_update_after_a_detection() {
        let cfg = PageHinkleyConfig {
            min_instances: 3,
            threshold: 1.0,
            ..PageHinkleyConfig::default()
        };
        let mut d = PageHinkley::new(cfg).unwrap();
        for _ in 0..5 {
            assert!(!d.observe(0.0).unwrap());
        }
        assert!(d.observe(10.0).unwrap());
        // Fresh state: n = 1, mean = the new value, and no detection before
        // min_instances values again.
        assert!(!d.observe(10.0).unwrap());
        assert_eq!(d.n, 1.0);
        assert_eq!(d.mean, 10.0);
        assert!(!d.observe(10.0).unwrap());
    }

    #[test]
    fn modes_pick_their_direction() {
        let run = |mode: PhMode, step: f64| -> bool {
            let cfg = PageHinkleyConfig {
                min_instances: 5,
                threshold: 5.0,
                mode,
                ..PageHinkleyConfig::default()
            };
            let mut d = PageHinkley::new(cfg).unwrap();
            let mut any = false;
            for i in 0..100 {
                any |= d.observe(if i < 50 { 0.0 } else { step }).unwrap();
            }
            any
        };
        assert!(run(PhMode::Up, 2.0));
        assert!(!run(PhMode::Up, -2.0));
        assert!(run(PhMode::Down, -2.0));
        assert!(!run(PhMode::Down, 2.0));
        assert!(run(PhMode::Both, 2.0) && run(PhMode::Both, -2.0));
    }

    #[test]
    fn hand_computed_statistics() {
        // x = 1, 3: means 1, 2; devs 0, 1; δ = 0.5, α = 1.
        let cfg = PageHinkleyConfig {
            min_instances: 1,
            delta: 0.5,
            threshold: 100.0,
            alpha: 1.0,
            mode: PhMode::Both,
        };
        let mut d = PageHinkley::new(cfg).unwrap();
        d.observe(1.0).unwrap();
        // m = −0.5 (min −0.5), M = 0.5 (max 0.5)
        assert_eq!(d.tests(), (0.0, 0.0));
        d.observe(3.0).unwrap();
        // m = −0.5 + 1 − 0.5 = 0 → up = 0.5; M = 0.5 + 1 + 0.5 = 2 → down = 0.
        assert_eq!(d.tests(), (0.5, 0.0));
        // M_max starts at −1, not −∞ (River): with δ = −2 the first M is −2,
        // below the start, so test_decrease = −1 − (−2) = 1 (it would be 0
        // with a −∞ start).
        let mut d = PageHinkley::new(PageHinkleyConfig { delta: -2.0, ..cfg }).unwrap();
        d.observe(5.0).unwrap();
        assert_eq!(d.tests().1, 1.0);
    }

    #[test]
    fn non_finite_is_skipped() {
        let mut d = PageHinkley::new(PageHinkleyConfig::default()).unwrap();
        let v = d.update(&Sample::scalar(f64::INFINITY));
        assert_eq!(v.skipped, Some(SkipReason::NonFinite));
        assert_eq!(d.n, 0.0);
        assert!(
            PageHinkley::new(PageHinkleyConfig {
                alpha: f64::NAN,
                ..PageHinkleyConfig::default()
            })
            .is_err()
        );
    }
}
