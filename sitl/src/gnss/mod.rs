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
//!
//! Modules:
//! - [`constellation`]: GPS-like sky / pseudolites, receiver clock.
//! - [`receiver`]: Gauss–Newton (eq 2–7), DOP, χ².
//! - [`spoofer`]: eq 13–14 and the attack library.
//! - [`rinex`], [`ephemeris`], [`klobuchar`], [`spp`]: the real-data path
//!   (RINEX 2.10 readers, IS-GPS-200 broadcast orbits, Klobuchar and
//!   Saastamoinen, the single-point solution with the same [`Receiver`]).
//!
//! The simulator's pseudoranges (eq 1) use satellite positions at the
//! reception epoch with no Sagnac term, and the receiver models exactly that;
//! the real-data path applies Earth rotation to the satellite positions
//! before calling the same solver.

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
pub use receiver::{Fix, MAX_SATS, Receiver, SolveError, VelocityFix, solve_velocity};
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
/// (cleared first; no allocation once it has grown).
///
/// The noise uses both values of each Box–Muller pair built from two
/// [`rng::uniform`] draws (half the transcendental work of one
/// [`rng::gaussian`] per satellite): ⌈N/2⌉ pairs per call when `sigma_m > 0`,
/// no draws otherwise, so the stream position depends only on N.
pub fn pseudoranges(
    truth_ecef: &Vector3<f64>,
    clock_bias_m: f64,
    sats: &[SatState],
    sigma_m: f64,
    rng: &mut Rng,
    out: &mut Vec<Measurement>,
) {
    out.clear();
    let mut spare: Option<f64> = None;
    for s in sats {
        let noise_m = if sigma_m > 0.0 {
            match spare.take() {
                Some(z) => sigma_m * z,
                None => {
                    let (z0, z1) = gaussian_pair(rng);
                    spare = Some(z1);
                    sigma_m * z0
                }
            }
        } else {
            0.0
        };
        out.push(Measurement {
            sat: *s,
            pseudorange_m: (truth_ecef - s.pos_ecef_m).norm() + clock_bias_m + noise_m,
        });
    }
}

/// Range rates ρ̇_i = e_i · v + ḋ + ε_i with e_i = (P − S_i)/‖P − S_i‖, the
/// line of sight from satellite i to the receiver at `pos_ecef`, v the
/// receiver's velocity (ECEF m/s), ḋ the clock drift (m/s) and
/// ε_i ~ N(0, σ²): the receiver's Doppler measurements (range rate = −λ·f_D),
/// one per satellite of `sats`, in the same order, written into `out`.
///
/// The satellites' own motion is left out on both sides: a receiver removes it
/// with the broadcast orbits before the velocity solve (IS-GPS-200 §20.3.3.4;
/// Misra & Enge, *Global Positioning System*, 2nd ed., §6.2.2), and the
/// simulator's solve ([`receiver::solve_velocity`]) models the result. Draws
/// like [`pseudoranges`]: ⌈N/2⌉ Box–Muller pairs when `sigma_m_s > 0`.
///
/// The first `overwritten` rates are about to be replaced (a spoofer rewrites
/// them, [`spoofer::Spoofer::rewritten`]): they are left at 0 and a Box–Muller
/// pair used by none of the others is skipped — its two uniforms drawn, not
/// transformed — so the stream and every kept value are exactly as if all were
/// computed.
#[allow(clippy::too_many_arguments)]
pub fn range_rates(
    pos_ecef: &Vector3<f64>,
    vel_ecef_m_s: &Vector3<f64>,
    clock_drift_m_s: f64,
    sats: &[SatState],
    sigma_m_s: f64,
    overwritten: usize,
    rng: &mut Rng,
    out: &mut Vec<f64>,
) {
    out.clear();
    let mut spare: Option<f64> = None;
    let n = sats.len();
    for (i, s) in sats.iter().enumerate() {
        let skipped = i < overwritten;
        // Sats 2j and 2j + 1 share Box–Muller pair j (as in `pseudoranges`).
        let noise = if sigma_m_s > 0.0 {
            if i % 2 == 1 {
                spare.take().map_or(0.0, |z| sigma_m_s * z)
            } else if skipped && (i + 1 >= n || i + 1 < overwritten) {
                // Neither of the pair's values is kept: advance the stream only.
                rng::uniform(rng);
                rng::uniform(rng);
                0.0
            } else {
                let (z0, z1) = gaussian_pair(rng);
                spare = Some(z1);
                sigma_m_s * z0
            }
        } else {
            0.0
        };
        out.push(if skipped {
            0.0
        } else {
            line_of_sight(pos_ecef, &s.pos_ecef_m).dot(vel_ecef_m_s) + clock_drift_m_s + noise
        });
    }
}

/// The unit vector from a satellite at `sat_ecef` to a receiver at `pos_ecef`
/// (the Jacobian row of ‖P − S‖ with respect to P, eq 4–5).
pub fn line_of_sight(pos_ecef: &Vector3<f64>, sat_ecef: &Vector3<f64>) -> Vector3<f64> {
    let d = pos_ecef - sat_ecef;
    let n = d.norm();
    if n > 0.0 { d / n } else { Vector3::zeros() }
}

/// Two independent standard normal draws (Box–Muller on two
/// [`rng::uniform`] draws; u1 ∈ (0, 1] so the logarithm is finite).
pub fn gaussian_pair(rng: &mut Rng) -> (f64, f64) {
    let u1 = 1.0 - rng::uniform(rng);
    let u2 = rng::uniform(rng);
    let r = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
    (r * c, r * s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overwritten_range_rates_keep_the_stream_and_every_kept_value() {
        let sat = |id: u8, x: f64| SatState {
            id,
            pos_ecef_m: Vector3::new(2.0e7, x, 1.0e7),
            elevation_rad: 1.0,
        };
        let p = Vector3::new(4.0e6, 1.0e5, 4.9e6);
        let v = Vector3::new(3.0, -2.0, 1.0);
        for n in [1usize, 4, 5, 8] {
            let sats: Vec<SatState> = (0..n).map(|i| sat(i as u8, 1.0e6 * i as f64)).collect();
            let mut full = Vec::new();
            let mut r_full = rng::seeded(9);
            range_rates(&p, &v, 0.3, &sats, 0.1, 0, &mut r_full, &mut full);
            for k in 0..=n {
                let mut part = Vec::new();
                let mut r = rng::seeded(9);
                range_rates(&p, &v, 0.3, &sats, 0.1, k, &mut r, &mut part);
                assert_eq!(
                    r, r_full,
                    "n {n}, overwritten {k}: the stream moved differently"
                );
                assert_eq!(part[k..], full[k..], "n {n}, overwritten {k}");
                assert!(part[..k].iter().all(|&x| x == 0.0));
            }
        }
    }

    #[test]
    fn pseudorange_noise_has_unit_moments_and_no_pair_correlation() {
        let sat = SatState {
            id: 1,
            pos_ecef_m: Vector3::new(2.0e7, 0.0, 0.0),
            elevation_rad: 1.0,
        };
        let sats = [sat; 2];
        let p = Vector3::zeros();
        let mut rng = rng::seeded(5);
        let mut out = Vec::new();
        let (mut m0, mut v0, mut v1, mut c01) = (0.0, 0.0, 0.0, 0.0);
        let n = 50_000;
        for _ in 0..n {
            pseudoranges(&p, 0.0, &sats, 2.0, &mut rng, &mut out);
            let a = (out[0].pseudorange_m - 2.0e7) / 2.0;
            let b = (out[1].pseudorange_m - 2.0e7) / 2.0;
            m0 += a;
            v0 += a * a;
            v1 += b * b;
            c01 += a * b;
        }
        let n = f64::from(n);
        assert!((m0 / n).abs() < 0.02);
        assert!((v0 / n - 1.0).abs() < 0.03 && (v1 / n - 1.0).abs() < 0.03);
        assert!((c01 / n).abs() < 0.02, "pair correlation {}", c01 / n);
        // Noise-free: exact geometry plus bias, and no draws.
        let before = rng.clone();
        pseudoranges(&p, 7.0, &sats, 0.0, &mut rng, &mut out);
        assert_eq!(out[0].pseudorange_m, 2.0e7 + 7.0);
        assert_eq!(rng, before);
    }
}
