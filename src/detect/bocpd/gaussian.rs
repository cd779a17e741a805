//! Model A, the paper's: x ~ N(μ, σ²) with σ² known and a Gaussian prior
//! N(μ0, σ0²) on the mean; the mean's posterior after n values is
//! N(μ_n, σ_n²), updated recursively (eq 17 in the σ0² → ∞ limit), and the
//! predictive is N(μ_n, σ² + σ_n²) (eq 18). The per-count constants are
//! cached in a table, so a step costs no logarithm per hypothesis.

use std::f64::consts::PI;

use super::model::{ConjugateModel, scalar_joint_update};
use crate::detect::{DetectError, check_param};

/// Model A: known observation variance σ², Gaussian prior N(μ0, σ0²) on the
/// mean; predictive N(μ_n, σ² + σ_n²).
///
/// The predictive variance depends on the run's count n only, not on its
/// data, so its constants (−½ ln(2π(σ² + σ_n²)), 1/(2(σ² + σ_n²)) and the
/// update gain) are cached per n in a table that grows with the longest run
/// alive (bounded by pruning): no logarithm per hypothesis per step, and
/// the per-run state is the one number μ_n.
#[derive(Debug, Clone)]
pub struct GaussianKnownVariance {
    mu0: f64,
    var0: f64,
    obs_var: f64,
    /// Per count n, the three [`GaussianKnownVariance::constants`] in
    /// separate columns (log_norm, inv_two_var, gain), so that runs with
    /// consecutive counts read them as contiguous slices.
    table: [Vec<f64>; 3],
}

/// Per-run statistics of [`GaussianKnownVariance`] (the count n is the
/// run length, passed alongside).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaussianStats {
    /// Posterior mean of the segment mean, μ_n.
    pub mean: f64,
}

impl GaussianKnownVariance {
    /// Build model A.
    ///
    /// # Errors
    /// `mu0` not finite, or `var0` / `obs_var` not finite and positive.
    pub fn new(mu0: f64, var0: f64, obs_var: f64) -> Result<Self, DetectError> {
        check_param("mu0", mu0, mu0.is_finite(), "must be finite")?;
        check_param(
            "var0",
            var0,
            var0.is_finite() && var0 > 0.0,
            "must be finite and > 0",
        )?;
        check_param(
            "obs-var",
            obs_var,
            obs_var.is_finite() && obs_var > 0.0,
            "must be finite and > 0",
        )?;
        Ok(Self {
            mu0,
            var0,
            obs_var,
            table: [Vec::new(), Vec::new(), Vec::new()],
        })
    }

    /// Prior mean μ0.
    pub fn mu0(&self) -> f64 {
        self.mu0
    }

    /// Prior variance σ0².
    pub fn var0(&self) -> f64 {
        self.var0
    }

    /// Observation variance σ².
    pub fn obs_var(&self) -> f64 {
        self.obs_var
    }

    /// The constants of a run holding n values: with 1/σ_n² = 1/σ0² + n/σ²,
    /// [−½ ln(2π(σ² + σ_n²)), 1/(2(σ² + σ_n²)), (1/σ²)/(1/σ0² + (n+1)/σ²)];
    /// the last is the gain of the update μ_{n+1} = μ_n + gain·(x − μ_n).
    pub fn constants(&self, n: u64) -> [f64; 3] {
        let obs_prec = 1.0 / self.obs_var;
        let prec = 1.0 / self.var0 + n as f64 * obs_prec;
        let var = self.obs_var + 1.0 / prec;
        [
            -0.5 * (2.0 * PI * var).ln(),
            0.5 / var,
            obs_prec / (prec + obs_prec),
        ]
    }

    #[inline]
    fn lookup(&self, n: u64) -> [f64; 3] {
        let i = usize::try_from(n).unwrap_or(usize::MAX);
        match (
            self.table[0].get(i),
            self.table[1].get(i),
            self.table[2].get(i),
        ) {
            (Some(&a), Some(&b), Some(&c)) => [a, b, c],
            _ => self.constants(n),
        }
    }

    /// When the runs' counts are consecutive (n0, n0 + 1, …: begin steps
    /// t − n0, t − n0 − 1, …) and cached, the table rows for them as slices.
    fn rows(&self, t: u64, begin: &[u64]) -> Option<(&[f64], &[f64], &[f64])> {
        let (&newest, &oldest) = (begin.first()?, begin.last()?);
        // Begin steps strictly decrease along the slice, so this span means consecutive.
        if newest - oldest + 1 != begin.len() as u64 {
            return None;
        }
        let n0 = usize::try_from(t - newest).ok()?;
        let end = n0.checked_add(begin.len())?;
        Some((
            self.table[0].get(n0..end)?,
            self.table[1].get(n0..end)?,
            self.table[2].get(n0..end)?,
        ))
    }
}

impl ConjugateModel for GaussianKnownVariance {
    type Stats = GaussianStats;

    fn prior(&self) -> GaussianStats {
        GaussianStats { mean: self.mu0 }
    }

    fn prepare(&mut self, longest_run: u64) {
        let need = usize::try_from(longest_run)
            .unwrap_or(usize::MAX)
            .saturating_add(2);
        while self.table[0].len() < need {
            let c = self.constants(self.table[0].len() as u64);
            for (col, v) in self.table.iter_mut().zip(c) {
                col.push(v);
            }
        }
    }

    fn merge(&self, parts: &[(GaussianStats, u64, f64)], n: u64) -> GaussianStats {
        // μ_n = (μ0/σ0² + n·m/σ²) / (1/σ0² + n/σ²), m the segment's mean.
        let (p0, p1) = (1.0 / self.var0, 1.0 / self.obs_var);
        let (mut wsum, mut msum) = (0.0, 0.0);
        for (st, k, w) in parts {
            if *k == 0 || w.is_nan() || *w <= 0.0 {
                continue;
            }
            let k = *k as f64;
            let m = ((p0 + k * p1) * st.mean - p0 * self.mu0) / (k * p1);
            wsum += w;
            msum += w * m;
        }
        if wsum.is_nan() || wsum <= 0.0 || n == 0 {
            return parts.first().map_or_else(|| self.prior(), |p| p.0);
        }
        let nf = n as f64;
        GaussianStats {
            mean: (p0 * self.mu0 + nf * p1 * (msum / wsum)) / (p0 + nf * p1),
        }
    }

    #[inline]
    fn log_predictive(&self, s: &GaussianStats, n: u64, x: f64) -> f64 {
        let [log_norm, inv_two_var, _] = self.lookup(n);
        let d = x - s.mean;
        log_norm - d * d * inv_two_var
    }

    #[inline]
    fn update(&self, s: &mut GaussianStats, n: u64, x: f64) {
        let [_, _, gain] = self.lookup(n);
        s.mean += gain * (x - s.mean);
    }

    fn joint_update_batch(
        &self,
        stats: &[GaussianStats],
        t: u64,
        begin: &[u64],
        lp: &[f64],
        x: f64,
        out: &mut [f64],
        next: &mut [GaussianStats],
    ) -> f64 {
        let Some((log_norm, inv_two_var, gain)) = self.rows(t, begin) else {
            return scalar_joint_update(self, stats, t, begin, lp, x, out, next);
        };
        // The common case: four lanes over contiguous columns, the predictive
        // and the update sharing d = x − μ_n, the max kept per lane.
        let mut m = [f64::NEG_INFINITY; 4];
        let (s4, s_rest) = stats.as_chunks::<4>();
        let (l4, l_rest) = lp.as_chunks::<4>();
        let (c4, c_rest) = log_norm.as_chunks::<4>();
        let (v4, v_rest) = inv_two_var.as_chunks::<4>();
        let (g4, g_rest) = gain.as_chunks::<4>();
        let (o4, o_rest) = out.as_chunks_mut::<4>();
        let (n4, n_rest) = next.as_chunks_mut::<4>();
        let inputs = s4.iter().zip(l4).zip(c4.iter().zip(v4).zip(g4));
        for (((s, l), ((c, v), g)), (o, nx)) in inputs.zip(o4.iter_mut().zip(n4.iter_mut())) {
            for k in 0..4 {
                let d = x - s[k].mean;
                let a = l[k] + (c[k] - d * d * v[k]);
                o[k] = a;
                nx[k] = GaussianStats {
                    mean: s[k].mean + g[k] * d,
                };
                m[k] = if a > m[k] { a } else { m[k] };
            }
        }
        let mut max = [m[0], m[1], m[2], m[3]]
            .into_iter()
            .fold(f64::NEG_INFINITY, |b, v| if v > b { v } else { b });
        let inputs = s_rest
            .iter()
            .zip(l_rest)
            .zip(c_rest.iter().zip(v_rest).zip(g_rest));
        for (((s, l), ((c, v), g)), (o, nx)) in inputs.zip(o_rest.iter_mut().zip(n_rest)) {
            let d = x - s.mean;
            let a = l + (c - d * d * v);
            *o = a;
            *nx = GaussianStats {
                mean: s.mean + g * d,
            };
            max = if a > max { a } else { max };
        }
        max
    }
}
