//! Portable, seeded randomness for the whole world.
//!
//! Every random draw in the simulator comes from a [`Rng`] that the caller
//! passes in. ChaCha8 is specified bit-for-bit by its algorithm, so the same
//! seed gives the same stream on every platform and every release of
//! `rand_chacha` 0.9. Gaussian draws use Box–Muller on two uniform `f64`s built
//! from 53 random bits each, which is equally portable (no platform `libm`
//! differences beyond IEEE `ln`, `sqrt`, `cos`).

use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

/// The simulator's RNG type.
pub type Rng = ChaCha8Rng;

/// A fresh RNG for `seed`.
pub fn seeded(seed: u64) -> Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A derived, independent stream: `stream` names the consumer (GNSS noise,
/// obstacle, clock …) so adding a consumer never shifts another's draws.
pub fn derived(seed: u64, stream: u64) -> Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// Uniform in [0, 1) with 53 bits of precision.
pub fn uniform(rng: &mut Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Uniform in [lo, hi).
pub fn uniform_in(rng: &mut Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * uniform(rng)
}

/// Standard normal draw (Box–Muller, one value per call; the pair's second
/// value is discarded so the stream position depends only on the call count).
pub fn gaussian(rng: &mut Rng) -> f64 {
    // u1 in (0, 1]: never ln(0).
    let u1 = 1.0 - uniform(rng);
    let u2 = uniform(rng);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream() {
        let mut a = seeded(7);
        let mut b = seeded(7);
        for _ in 0..100 {
            assert_eq!(gaussian(&mut a).to_bits(), gaussian(&mut b).to_bits());
        }
    }

    #[test]
    fn gaussian_moments() {
        let mut rng = seeded(1);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| gaussian(&mut rng)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "var {var}");
    }

    #[test]
    fn derived_streams_differ() {
        let mut a = derived(3, 1);
        let mut b = derived(3, 2);
        assert_ne!(a.next_u64(), b.next_u64());
    }
}
