//! Adam over a flat f32 parameter slice (Kingma & Ba 2015, Algorithm 1).
//!
//! `m ← β1·m + (1−β1)·g`, `v ← β2·v + (1−β2)·g²`,
//! `θ ← θ − lr·m̂/(√v̂ + ε)` with the bias corrections `m̂ = m/(1−β1ᵗ)`,
//! `v̂ = v/(1−β2ᵗ)`. The moment buffers are allocated once, for the length
//! given at construction; every step checks the slices match it.

use super::NnError;
use super::gemm::check_len;

/// Adam's hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f32,
    /// First-moment decay β1.
    pub beta1: f32,
    /// Second-moment decay β2.
    pub beta2: f32,
    /// ε added to √v̂.
    pub eps: f32,
}

impl Default for AdamConfig {
    /// The paper's lr = 1e-3 with Kingma & Ba's defaults.
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// Adam state for one parameter vector.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    /// Hyper-parameters.
    pub config: AdamConfig,
    m: Vec<f32>,
    v: Vec<f32>,
    t: u64,
}

impl Adam {
    /// Zero moments for `n` parameters.
    pub fn new(n: usize, config: AdamConfig) -> Self {
        Self {
            config,
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// One update of `params` along `grads` (∂L/∂θ, minimised).
    ///
    /// # Errors
    /// [`NnError::Shape`] if either slice differs from the size given at construction.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) -> Result<(), NnError> {
        check_len("adam params", params.len(), self.m.len())?;
        check_len("adam grads", grads.len(), self.m.len())?;
        self.t += 1;
        let AdamConfig {
            lr,
            beta1,
            beta2,
            eps,
        } = self.config;
        let t = self.t.min(i32::MAX as u64) as i32;
        let bc1 = 1.0 - f64::from(beta1).powi(t);
        let bc2 = 1.0 - f64::from(beta2).powi(t);
        // Fold the corrections into the step: lr·√bc2/bc1 · m/(√v + ε·√bc2).
        let step = (f64::from(lr) * bc2.sqrt() / bc1) as f32;
        let eps_hat = (f64::from(eps) * bc2.sqrt()) as f32;
        for (((p, &g), m), v) in params
            .iter_mut()
            .zip(grads)
            .zip(self.m.iter_mut())
            .zip(self.v.iter_mut())
        {
            *m = beta1 * *m + (1.0 - beta1) * g;
            *v = beta2 * *v + (1.0 - beta2) * g * g;
            *p -= step * *m / (v.sqrt() + eps_hat);
        }
        Ok(())
    }
}

/// Polyak (soft) target update `θ' ← τ·θ + (1−τ)·θ'` (DDPG, Lillicrap et al.).
///
/// # Errors
/// [`NnError::Shape`] if the slices differ in length.
pub fn soft_update(target: &mut [f32], source: &[f32], tau: f32) -> Result<(), NnError> {
    check_len("soft update", source.len(), target.len())?;
    for (t, &s) in target.iter_mut().zip(source) {
        *t = tau * s + (1.0 - tau) * *t;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adam_minimises_a_quadratic() {
        // f(θ) = Σ (θ_i − i)², gradient 2(θ_i − i).
        let mut theta = vec![5.0f32; 4];
        let mut opt = Adam::new(
            4,
            AdamConfig {
                lr: 0.05,
                ..AdamConfig::default()
            },
        );
        for _ in 0..2000 {
            let g: Vec<f32> = theta
                .iter()
                .enumerate()
                .map(|(i, t)| 2.0 * (t - i as f32))
                .collect();
            opt.step(&mut theta, &g).unwrap();
        }
        for (i, t) in theta.iter().enumerate() {
            assert!((t - i as f32).abs() < 1e-2, "θ{i} = {t}");
        }
        assert_eq!(opt.steps(), 2000);
    }

    #[test]
    fn first_adam_step_is_lr_times_sign() {
        // With bias correction the first step is ≈ lr·sign(g) for any |g| ≫ ε.
        let mut theta = vec![0.0f32, 0.0];
        let mut opt = Adam::new(2, AdamConfig::default());
        opt.step(&mut theta, &[3.0, -0.01]).unwrap();
        assert!((theta[0] + 1e-3).abs() < 1e-6, "{}", theta[0]);
        assert!((theta[1] - 1e-3).abs() < 1e-6, "{}", theta[1]);
    }

    #[test]
    fn adam_rejects_wrong_length() {
        let mut opt = Adam::new(3, AdamConfig::default());
        let mut p = vec![0.0; 2];
        assert!(matches!(
            opt.step(&mut p, &[0.0, 0.0]),
            Err(NnError::Shape { .. })
        ));
    }

    #[test]
    fn soft_update_interpolates() {
        let mut t = vec![0.0f32, 10.0];
        soft_update(&mut t, &[1.0, 0.0], 0.25).unwrap();
        assert_eq!(t, vec![0.25, 7.5]);
    }
}
