//! The receiver: Gauss–Newton least squares on pseudoranges (eq 2–7).
//! CONTRACT STUB: the GNSS work replaces the bodies; keep the names.

use super::Measurement;
use nalgebra::Vector3;

/// Most satellites one fix uses (residual storage is fixed-size).
pub const MAX_SATS: usize = 32;

/// A position fix with the receiver's diagnostics.
#[derive(Debug, Clone, PartialEq)]
pub struct Fix {
    /// Position, ECEF metres.
    pub pos_ecef_m: Vector3<f64>,
    /// Receiver clock bias b, metres.
    pub clock_bias_m: f64,
    /// Post-fit residuals δ_i, metres, first `sats` entries valid.
    pub residuals_m: [f64; MAX_SATS],
    /// Satellites used.
    pub sats: usize,
    /// Gauss–Newton iterations taken.
    pub iterations: u32,
    pub gdop: f64,
    pub pdop: f64,
    pub hdop: f64,
    pub vdop: f64,
    /// χ² statistic: Σ δ_i² / σ², with `sats − 4` degrees of freedom.
    pub chi2: f64,
}

/// Why a fix could not be had. Never a NaN position.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    #[error("too few satellites: {have} (need at least 4)")]
    TooFewSatellites { have: usize },
    #[error("solution diverged after {iterations} iterations")]
    Diverged { iterations: u32 },
    #[error("singular geometry")]
    Singular,
}

/// The receiver, warm-started from its last fix.
#[derive(Debug, Clone)]
pub struct Receiver {
    _sigma_m: f64,
}

impl Receiver {
    /// A receiver whose code noise is `sigma_m` (for χ²).
    pub fn new(sigma_m: f64) -> Self {
        Self { _sigma_m: sigma_m }
    }

    /// Solve for [X, Y, Z, b].
    ///
    /// # Errors
    /// Too few satellites, singular geometry or divergence.
    pub fn solve(&mut self, _meas: &[Measurement]) -> Result<Fix, SolveError> {
        todo!("issue 2: receiver")
    }
}
