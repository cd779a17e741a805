//! Conventional signal thresholding, the baseline a GNSS engineer would field
//! first: two checks on the receiver's own diagnostics, alarm when either
//! fires.
//!
//! 1. **χ² residual test (RAIM fault detection).** The receiver's post-fit
//!    residuals δ_i (eq 3 at the converged fix of eq 7) give
//!    T = Σ δ_i² / σ², which under no fault is χ² with N − 4 degrees of
//!    freedom (N satellites, 4 unknowns X, Y, Z, b). Alarm when T exceeds the
//!    upper-tail quantile at the chosen false-alarm probability P_fa
//!    (special.rs: Q(k/2, x/2) = P_fa). With N ≤ 4 there is no redundancy and
//!    the test cannot fire.
//! 2. **Position-innovation gate.** With the kinematics of eq 8,
//!    P_t ≈ P_{t−1} + dt·ū_{t−1}, so the innovation
//!    ν_t = |P̂_t − (P̂_{t−1} + dt·ū_{t−1})| should stay within k·σ (σ the
//!    position noise, metres; k = 5 like an EKF's innovation gate). Alarm
//!    when ν_t > k·σ. Skipped when the previous fix or command is missing.
//!
//! A drift-evasive spoofer keeps both small by construction (consistent
//! pseudoranges, slow drift): that is why this is the baseline.

use super::special::chi2_isf;
use super::{
    DetectError, Detector, Diagnostics, GnssDiagnostics, Sample, SkipReason, Verdict, check_param,
};

/// Degrees of freedom whose χ² limits are computed once at construction.
const CACHED_DOF: usize = 64;

/// Settings of [`SignalThreshold`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThresholdConfig {
    /// False-alarm probability of the χ² test per fix, P_fa ∈ (0, 1).
    pub p_fa: f64,
    /// Gate width in standard deviations, k.
    pub gate_k: f64,
    /// Position noise σ, metres.
    pub sigma_m: f64,
}

impl Default for ThresholdConfig {
    fn default() -> Self {
        Self {
            p_fa: 1e-3,
            gate_k: 5.0,
            sigma_m: 1.0,
        }
    }
}

/// The χ² test plus the innovation gate.
#[derive(Debug, Clone)]
pub struct SignalThreshold {
    cfg: ThresholdConfig,
    /// χ² limit for dof = index + 1.
    chi2_limits: Vec<f64>,
}

impl SignalThreshold {
    /// Build the detector (computes the χ² limits for 1..=64 degrees of freedom).
    ///
    /// # Errors
    /// `p_fa` outside (0, 1), or `gate_k` / `sigma_m` not finite and positive.
    pub fn new(cfg: ThresholdConfig) -> Result<Self, DetectError> {
        check_param(
            "p-fa",
            cfg.p_fa,
            cfg.p_fa > 0.0 && cfg.p_fa < 1.0,
            "must be in (0, 1)",
        )?;
        check_param(
            "gate-k",
            cfg.gate_k,
            cfg.gate_k.is_finite() && cfg.gate_k > 0.0,
            "must be finite and > 0",
        )?;
        check_param(
            "sigma-m",
            cfg.sigma_m,
            cfg.sigma_m.is_finite() && cfg.sigma_m > 0.0,
            "must be finite and > 0",
        )?;
        let chi2_limits = (1..=CACHED_DOF)
            .map(|k| chi2_isf(cfg.p_fa, k as f64).unwrap_or(f64::INFINITY))
            .collect();
        Ok(Self { cfg, chi2_limits })
    }

    /// The χ² limit for `dof` degrees of freedom (`None` for dof = 0).
    pub fn chi2_limit(&self, dof: usize) -> Option<f64> {
        if dof == 0 {
            return None;
        }
        match self.chi2_limits.get(dof - 1) {
            Some(&l) => Some(l),
            None => chi2_isf(self.cfg.p_fa, dof as f64),
        }
    }

    /// The innovation |P̂_t − (P̂_{t−1} + dt·ū_{t−1})|, metres, if the context exists.
    pub fn innovation_m(g: &GnssDiagnostics) -> Option<f64> {
        let prev = g.prev_fix_enu_m?;
        let vel = g.prev_cmd_vel_enu_m_s?;
        if !(g.dt_s.is_finite() && g.dt_s >= 0.0) {
            return None;
        }
        let mut s = 0.0;
        for i in 0..3 {
            let e = g.fix_enu_m[i] - (prev[i] + g.dt_s * vel[i]);
            s += e * e;
        }
        let n = s.sqrt();
        n.is_finite().then_some(n)
    }
}

impl Detector for SignalThreshold {
    fn update(&mut self, sample: &Sample) -> Verdict {
        let Some(g) = sample.gnss.as_ref() else {
            return Verdict::skipped(SkipReason::MissingDiagnostics);
        };
        if !(g.chi2.is_finite() && g.fix_enu_m.iter().all(|v| v.is_finite())) {
            return Verdict::skipped(SkipReason::MissingDiagnostics);
        }
        let chi2_limit = self.chi2_limit(g.sats.saturating_sub(4));
        let chi2_alarm = chi2_limit.is_some_and(|l| g.chi2 > l);
        let innovation_m = Self::innovation_m(g);
        let innovation_limit_m = self.cfg.gate_k * self.cfg.sigma_m;
        let innovation_alarm = innovation_m.is_some_and(|v| v > innovation_limit_m);
        Verdict {
            alarm: chi2_alarm || innovation_alarm,
            skipped: None,
            diagnostics: Diagnostics::Threshold {
                chi2: g.chi2,
                chi2_limit,
                innovation_m,
                innovation_limit_m,
                chi2_alarm,
                innovation_alarm,
            },
        }
    }

    fn reset(&mut self) {}

    fn name(&self) -> &'static str {
        "signal-threshold"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn diag(chi2: f64, sats: usize) -> GnssDiagnostics {
        GnssDiagnostics {
            chi2,
            sats,
            fix_enu_m: [10.0, 0.0, 5.0],
            prev_fix_enu_m: Some([9.0, 0.0, 5.0]),
            prev_cmd_vel_enu_m_s: Some([1.0, 0.0, 0.0]),
            dt_s: 1.0,
        }
    }

    fn sample(g: GnssDiagnostics) -> Sample {
        Sample {
            value: 0.0,
            gnss: Some(g),
        }
    }

    #[test]
    fn chi2_test_uses_n_minus_4_dof() {
        let mut d = SignalThreshold::new(ThresholdConfig {
            p_fa: 0.05,
            ..ThresholdConfig::default()
        })
        .unwrap();
        // 8 satellites → 4 dof → limit 9.488 (χ² table).
        assert!((d.chi2_limit(4).unwrap() - 9.488).abs() < 1e-3);
        assert!(!d.update(&sample(diag(9.4, 8))).alarm);
        let v = d.update(&sample(diag(9.6, 8)));
        assert!(v.alarm);
        assert!(matches!(
            v.diagnostics,
            Diagnostics::Threshold {
                chi2_alarm: true,
                innovation_alarm: false,
                ..
            }
        ));
        // 4 satellites: no redundancy, never fires on χ².
        assert!(!d.update(&sample(diag(1e9, 4))).alarm);
        // Beyond the cache still works.
        assert!(d.chi2_limit(100).unwrap() > 100.0);
    }

    #[test]
    fn innovation_gate() {
        let mut d = SignalThreshold::new(ThresholdConfig::default()).unwrap();
        // Predicted 9 + 1·1 = 10: innovation 0.
        let g = diag(0.0, 8);
        assert_eq!(SignalThreshold::innovation_m(&g), Some(0.0));
        assert!(!d.update(&sample(g)).alarm);
        // 6 m off in north: > 5·1 m.
        let g = GnssDiagnostics {
            fix_enu_m: [10.0, 6.0, 5.0],
            ..g
        };
        let v = d.update(&sample(g));
        assert!(v.alarm);
        assert!(matches!(
            v.diagnostics,
            Diagnostics::Threshold {
                innovation_alarm: true,
                ..
            }
        ));
        // 4 m off: inside the gate.
        let g = GnssDiagnostics {
            fix_enu_m: [10.0, 4.0, 5.0],
            ..g
        };
        assert!(!d.update(&sample(g)).alarm);
        // No previous fix: gate skipped.
        let g = GnssDiagnostics {
            prev_fix_enu_m: None,
            fix_enu_m: [100.0, 0.0, 0.0],
            ..g
        };
        assert!(!d.update(&sample(g)).alarm);
    }

    #[test]
    fn missing_diagnostics_are_skipped() {
        let mut d = SignalThreshold::new(ThresholdConfig::default()).unwrap();
        assert_eq!(
            d.update(&Sample::scalar(1.0)).skipped,
            Some(SkipReason::MissingDiagnostics)
        );
        assert_eq!(
            d.update(&sample(diag(f64::NAN, 8))).skipped,
            Some(SkipReason::MissingDiagnostics)
        );
        assert!(
            SignalThreshold::new(ThresholdConfig {
                p_fa: 1.0,
                ..ThresholdConfig::default()
            })
            .is_err()
        );
    }
}
