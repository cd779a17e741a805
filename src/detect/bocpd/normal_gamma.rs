//! Model B: a Normal-Gamma prior (μ0, κ0, α0, β0) on mean and precision,
//! so the predictive is a Student-t with 2α_n degrees of freedom (Murphy
//! 2007, eq 110). Each run caches its predictive's normalising constant and
//! scale, refreshed by every update.

use std::f64::consts::PI;

use super::model::ConjugateModel;
use crate::detect::special::ln_gamma;
use crate::detect::{DetectError, check_param};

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

    fn merge(&self, parts: &[(NormalGammaStats, u64, f64)], n: u64) -> NormalGammaStats {
        // A run's statistics are the prior plus its k values' Σx and Σx²:
        // κ = κ0 + k, κμ = κ0μ0 + Σx, 2β = 2β0 + Σx² + κ0μ0² − κμ². The
        // weighted per-observation moments m1 = Σx/k, m2 = Σx²/k keep m2 ≥ m1²
        // (Jensen), so the rebuilt β ≥ β0 > 0.
        let (k0, m0) = (self.kappa0, self.mu0);
        let (mut wsum, mut s1, mut s2) = (0.0, 0.0, 0.0);
        for (st, _, w) in parts {
            let k = st.kappa - k0;
            if k.is_nan() || k <= 0.0 || w.is_nan() || *w <= 0.0 {
                continue;
            }
            let sx = st.kappa * st.mu - k0 * m0;
            let sxx = 2.0 * (st.beta - self.beta0) + st.kappa * st.mu * st.mu - k0 * m0 * m0;
            wsum += w;
            s1 += w * sx / k;
            s2 += w * sxx / k;
        }
        if wsum.is_nan() || wsum <= 0.0 || n == 0 {
            return parts.first().map_or_else(|| self.prior(), |p| p.0);
        }
        let (m1, m2) = (s1 / wsum, (s2 / wsum).max((s1 / wsum).powi(2)));
        let nf = n as f64;
        let kappa = k0 + nf;
        let mu = (k0 * m0 + nf * m1) / kappa;
        let beta = self.beta0 + 0.5 * (nf * m2 + k0 * m0 * m0 - kappa * mu * mu);
        Self::stats(mu, kappa, self.alpha0 + 0.5 * nf, beta.max(self.beta0))
    }

    #[inline]
    fn log_predictive(&self, s: &NormalGammaStats, _n: u64, x: f64) -> f64 {
        // Student-t: Γ((ν+1)/2)/(Γ(ν/2) √(νπ) s) · (1 + (x−μ)²/(ν s²))^{−(ν+1)/2}, ν = 2α.
        let d = x - s.mu;
        s.log_norm - (s.alpha + 0.5) * (d * d * s.inv_nu_scale2).ln_1p()
    }

    #[inline]
    fn update(&self, s: &mut NormalGammaStats, _n: u64, x: f64) {
        let d = x - s.mu;
        let kappa = s.kappa + 1.0;
        let mu = (s.kappa * s.mu + x) / kappa;
        let alpha = s.alpha + 0.5;
        let beta = s.beta + s.kappa * d * d / (2.0 * kappa);
        *s = Self::stats(mu, kappa, alpha, beta);
    }
}
