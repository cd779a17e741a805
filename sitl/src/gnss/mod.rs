//! GNSS: satellites, pseudoranges (eq 1), the receiver (eq 2–7), real RINEX
//! data, and the spoofer (eq 13–14).
//!
//! CONTRACT (agreed between the world and the GNSS work; keep these names and
//! shapes, add freely). All positions ECEF metres unless the name says `enu`.
//!
//! ```text
//! Constellation::new(&ConstellationConfig, &LocalFrame, &mut Rng) -> Result<Constellation, GnssError>
//! Constellation::visible(&self, t_s, receiver_ecef, &mut Vec<SatState>)   // above the mask, sorted by id
//! ReceiverClock::new(&ClockConfig, &mut Rng); .bias_m(); .step(dt_s, &mut Rng)
//! pseudoranges(truth_ecef, clock_bias_m, &[SatState], sigma_m, &mut Rng, &mut Vec<Measurement>)   // eq 1
//! Receiver::new(sigma_m); Receiver::solve(&mut self, &[Measurement]) -> Result<Fix, SolveError>  // eq 2-7, warm start
//! Spoofer::new(AttackKind, &AttackParams, &LocalFrame); Spoofer::apply(&mut self, &SpoofContext, &mut Vec<Measurement>, &mut Rng)
//! ```

pub mod constellation;
pub mod ephemeris;
pub mod klobuchar;
pub mod receiver;
pub mod rinex;
pub mod spoofer;
pub mod spp;

pub use constellation::{
    ClockConfig, Constellation, ConstellationConfig, DEFAULT_PSEUDOLITES_ENU_M, Preset,
    ReceiverClock,
};
pub use receiver::{Fix, MAX_SATS, Receiver, SolveError};
pub use spoofer::{
    AttackKind, AttackParamError, AttackParams, REPLAY_HISTORY, SpoofContext, Spoofer,
    UnknownAttack,
};

use crate::rng::{self, Rng};
use nalgebra::Vector3;

/// Speed of light in vacuum, m/s (IS-GPS-200 value).
pub const SPEED_OF_LIGHT_M_S: f64 = 299_792_458.0;

/// One satellite (or pseudolite) at an epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SatState {
    /// PRN / transmitter id.
    pub id: u8,
    /// Position, ECEF metres.
    pub pos_ecef_m: Vector3<f64>,
    /// Elevation seen from the receiver, radians.
    pub elevation_rad: f64,
}

/// One pseudorange κ_i with the satellite it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    pub sat: SatState,
    /// κ_i, metres.
    pub pseudorange_m: f64,
}

/// Errors building the GNSS pieces from configuration.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GnssError {
    #[error("gnss: {field}: {reason}")]
    Config { field: &'static str, reason: String },
}

/// Pseudoranges per eq 1: κ_i = ‖P − S_i‖ + b + ε_i with ε_i ~ N(0, σ²),
/// one per satellite of `sats`, in the same order, written into `out`
/// (cleared first; no allocation once it has grown). One Gaussian draw per
/// satellite when `sigma_m > 0`, none otherwise.
pub fn pseudoranges(
    truth_ecef: &Vector3<f64>,
    clock_bias_m: f64,
    sats: &[SatState],
    sigma_m: f64,
    rng: &mut Rng,
    out: &mut Vec<Measurement>,
) {
    out.clear();
    for s in sats {
        let noise_m = if sigma_m > 0.0 {
            sigma_m * rng::gaussian(rng)
        } else {
            0.0
        };
        out.push(Measurement {
            sat: *s,
            pseudorange_m: (truth_ecef - s.pos_ecef_m).norm() + clock_bias_m + noise_m,
        });
    }
}
