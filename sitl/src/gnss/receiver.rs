//! The receiver: Gauss–Newton least squares on pseudoranges (eq 2–7).
//!
//! State x = [X, Y, Z, b] (ECEF metres, clock bias metres). Each iteration k
//! predicts κ̂_i = ‖P^(k) − S_i‖ + b^(k) (eq 2), forms residuals
//! δ_i = κ_i − κ̂_i (eq 3) and Jacobian rows H_i = [(P^(k) − S_i)/‖P^(k) − S_i‖, 1]
//! (eq 4–5), solves the normal equations ΔP = (HᵀH)⁻¹Hᵀδ (eq 6) with a
//! fixed-size 4×4 Cholesky factorisation, and steps P^(k+1) = P^(k) + ΔP (eq 7).
//!
//! Invariants:
//! - at most [`MAX_ITERATIONS`] iterations; converged when ‖ΔP‖ < [`CONVERGED_M`];
//! - warm start from the last fix; a cold start (first fix, or after a failed
//!   warm start) begins at the guess given to [`Receiver::with_guess`] or the
//!   Earth's centre, and then, if that fails, at the transmitters' centroid
//!   (which is what makes near-field pseudolite geometries converge);
//! - never returns a NaN: non-finite states are [`SolveError::Diverged`],
//!   an ill-conditioned HᵀH is [`SolveError::Singular`];
//! - no allocation: the normal equations accumulate row by row.
//!
//! Diagnostics at the solution: post-fit residuals, χ² = Σδ²/σ² (N − 4
//! degrees of freedom), and DOPs from Q = (HᵀH)⁻¹: GDOP = √tr Q,
//! PDOP = √(Q_xx + Q_yy + Q_zz), and HDOP/VDOP from the position block
//! rotated into the local East-North-Up frame at the fix.

use super::Measurement;
use crate::geo::WGS84_E2;
use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};

/// Most satellites one fix uses (residual storage is fixed-size).
pub const MAX_SATS: usize = 32;
/// Gauss–Newton iteration limit.
pub const MAX_ITERATIONS: u32 = 10;
/// Convergence threshold on ‖ΔP‖ (4-vector, metres).
pub const CONVERGED_M: f64 = 1e-4;
/// A position farther than this from the Earth's centre counts as divergence, metres.
const DIVERGED_M: f64 = 1e9;
/// A clock bias larger than this (≈ 333 s, room for a 60 s replay delay)
/// counts as divergence, metres.
const DIVERGED_CLOCK_M: f64 = 1e11;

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

impl Fix {
    /// The valid post-fit residuals.
    pub fn residuals(&self) -> &[f64] {
        &self.residuals_m[..self.sats.min(MAX_SATS)]
    }

    /// Degrees of freedom of [`Fix::chi2`] (N − 4).
    pub fn dof(&self) -> usize {
        self.sats.saturating_sub(4)
    }
}

/// Why a fix could not be had. Never a NaN position.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    #[error("too few satellites: {have} (need at least 4)")]
    TooFewSatellites { have: usize },
    #[error("too many satellites: {have} (at most {MAX_SATS})")]
    TooManySatellites { have: usize },
    #[error("solution diverged after {iterations} iterations")]
    Diverged { iterations: u32 },
    #[error("singular geometry")]
    Singular,
    #[error("non-finite measurement for satellite {id}")]
    NonFinite { id: u8 },
}

/// The receiver, warm-started from its last fix.
#[derive(Debug, Clone)]
pub struct Receiver {
    sigma_m: f64,
    cold_guess: Vector4<f64>,
    last: Option<Vector4<f64>>,
}

impl Receiver {
    /// A receiver whose code noise is `sigma_m` (for χ²); cold start at the
    /// Earth's centre with zero clock bias.
    pub fn new(sigma_m: f64) -> Self {
        Self {
            sigma_m,
            cold_guess: Vector4::zeros(),
            last: None,
        }
    }

    /// A receiver whose cold start begins at `guess_ecef_m` (zero clock).
    pub fn with_guess(sigma_m: f64, guess_ecef_m: Vector3<f64>) -> Self {
        Self {
            sigma_m,
            cold_guess: Vector4::new(guess_ecef_m.x, guess_ecef_m.y, guess_ecef_m.z, 0.0),
            last: None,
        }
    }

    /// The code noise σ used for χ², metres.
    pub fn sigma_m(&self) -> f64 {
        self.sigma_m
    }

    /// Forget the last fix: the next solve is a cold start.
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Solve for [X, Y, Z, b] (eq 2–7), warm-started from the last fix.
    /// A successful fix becomes the next warm start; a failure leaves the
    /// warm start untouched.
    ///
    /// # Errors
    /// Fewer than 4 or more than [`MAX_SATS`] measurements, a non-finite
    /// measurement, singular geometry or divergence.
    pub fn solve(&mut self, meas: &[Measurement]) -> Result<Fix, SolveError> {
        let n = meas.len();
        if n < 4 {
            return Err(SolveError::TooFewSatellites { have: n });
        }
        if n > MAX_SATS {
            return Err(SolveError::TooManySatellites { have: n });
        }
        if let Some(m) = meas.iter().find(|m| {
            !m.pseudorange_m.is_finite() || !m.sat.pos_ecef_m.iter().all(|v| v.is_finite())
        }) {
            return Err(SolveError::NonFinite { id: m.sat.id });
        }
        let mut first_err = None;
        if let Some(warm) = self.last {
            match self.iterate(meas, warm) {
                Ok(fix) => return Ok(self.accept(fix)),
                Err(e) => first_err = Some(e),
            }
        }
        match self.iterate(meas, self.cold_guess) {
            Ok(fix) => return Ok(self.accept(fix)),
            Err(e) => {
                first_err.get_or_insert(e);
            }
        }
        // Centroid of the transmitters, with the clock from the mean residual.
        let mut c = Vector3::zeros();
        for m in meas {
            c += m.sat.pos_ecef_m;
        }
        c /= n as f64;
        match self.iterate(meas, Vector4::new(c.x, c.y, c.z, 0.0)) {
            Ok(fix) => Ok(self.accept(fix)),
            Err(e) => Err(first_err.unwrap_or(e)),
        }
    }

    fn accept(&mut self, fix: Fix) -> Fix {
        self.last = Some(Vector4::new(
            fix.pos_ecef_m.x,
            fix.pos_ecef_m.y,
            fix.pos_ecef_m.z,
            fix.clock_bias_m,
        ));
        fix
    }

    /// Gauss–Newton from `x0`.
    fn iterate(&self, meas: &[Measurement], x0: Vector4<f64>) -> Result<Fix, SolveError> {
        let mut x = x0;
        let mut iterations = 0;
        let mut rows = [Vector4::zeros(); MAX_SATS];
        let mut resid = [0.0; MAX_SATS];
        loop {
            let (hth, htd) = normal_equations(meas, &x, &mut rows, &mut resid);
            let chol = hth.cholesky().ok_or(SolveError::Singular)?;
            let dx = chol.solve(&htd); // eq 6
            x += dx; // eq 7
            iterations += 1;
            if !x.iter().all(|v| v.is_finite())
                || x.xyz().norm() > DIVERGED_M
                || x.w.abs() > DIVERGED_CLOCK_M
            {
                return Err(SolveError::Diverged { iterations });
            }
            if dx.norm() < CONVERGED_M {
                // Post-fit residuals δ − HΔ (exact to O(‖Δ‖²/range) < 1e-14 m
                // here) and Q = (HᵀH)⁻¹ from the last linearisation.
                for (r, h) in resid.iter_mut().zip(&rows).take(meas.len()) {
                    *r -= h.dot(&dx);
                }
                return self.diagnostics(meas.len(), &x, &resid, &chol.inverse(), iterations);
            }
            if iterations >= MAX_ITERATIONS {
                return Err(SolveError::Diverged { iterations });
            }
        }
    }

    /// χ² and DOPs at the solution `x` from its residuals and Q = (HᵀH)⁻¹.
    fn diagnostics(
        &self,
        sats: usize,
        x: &Vector4<f64>,
        resid: &[f64; MAX_SATS],
        q: &Matrix4<f64>,
        iterations: u32,
    ) -> Result<Fix, SolveError> {
        let p = x.xyz();
        let sum_sq: f64 = resid[..sats].iter().map(|d| d * d).sum();
        let up = Vector3::new(p.x, p.y, p.z / (1.0 - WGS84_E2));
        let up = up.try_normalize(0.0).unwrap_or_else(Vector3::z);
        let east = Vector3::new(-p.y, p.x, 0.0)
            .try_normalize(0.0)
            .unwrap_or_else(Vector3::x);
        let north = up.cross(&east);
        let r = Matrix3::from_rows(&[east.transpose(), north.transpose(), up.transpose()]);
        let q_pos = q.fixed_view::<3, 3>(0, 0).into_owned();
        let q_enu = r * q_pos * r.transpose();
        let sigma2 = self.sigma_m * self.sigma_m;
        let fix = Fix {
            pos_ecef_m: p,
            clock_bias_m: x.w,
            residuals_m: *resid,
            sats,
            iterations,
            gdop: q.trace().max(0.0).sqrt(),
            pdop: (q[(0, 0)] + q[(1, 1)] + q[(2, 2)]).max(0.0).sqrt(),
            hdop: (q_enu[(0, 0)] + q_enu[(1, 1)]).max(0.0).sqrt(),
            vdop: q_enu[(2, 2)].max(0.0).sqrt(),
            chi2: if sigma2 > 0.0 { sum_sq / sigma2 } else { 0.0 },
        };
        if fix.gdop.is_finite() && fix.chi2.is_finite() {
            Ok(fix)
        } else {
            Err(SolveError::Singular)
        }
    }
}

/// A velocity solution from range rates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityFix {
    /// Velocity, ECEF m/s.
    pub vel_ecef_m_s: Vector3<f64>,
    /// Receiver clock drift ḃ, m/s.
    pub clock_drift_m_s: f64,
    /// 1σ of each horizontal velocity component, m/s: σ_ρ̇ · √((Q_ee + Q_nn)/2),
    /// Q = (HᵀH)⁻¹ rotated to ENU (what GPS_RAW_INT's `vel_acc` carries).
    pub sigma_h_m_s: f64,
}

/// The velocity solve: least squares on the range rates ρ̇_i = e_i · v + ḃ + ε_i
/// ([`super::range_rates`]) with the position fix's geometry, x = [v, ḃ] =
/// (HᵀH)⁻¹Hᵀρ̇, H_i = [e_i, 1] the rows of eq 4–5 at the fix (the problem is
/// linear: one step, no iteration; Misra & Enge, *Global Positioning System*,
/// 2nd ed., §6.2.2). `sigma_m_s` is the range-rate noise for `sigma_h_m_s`.
///
/// # Errors
/// Fewer than 4 rates, a count that does not match `meas`, a non-finite rate,
/// or singular geometry.
pub fn solve_velocity(
    fix: &Fix,
    meas: &[Measurement],
    rates_m_s: &[f64],
    sigma_m_s: f64,
) -> Result<VelocityFix, SolveError> {
    let n = meas.len();
    if n < 4 || rates_m_s.len() != n {
        return Err(SolveError::TooFewSatellites {
            have: n.min(rates_m_s.len()),
        });
    }
    if let Some((m, _)) = meas.iter().zip(rates_m_s).find(|(_, r)| !r.is_finite()) {
        return Err(SolveError::NonFinite { id: m.sat.id });
    }
    let p = fix.pos_ecef_m;
    let mut hth = Matrix4::zeros();
    let mut htz = Vector4::zeros();
    for (m, &z) in meas.iter().zip(rates_m_s) {
        let e = super::line_of_sight(&p, &m.sat.pos_ecef_m);
        let h = Vector4::new(e.x, e.y, e.z, 1.0);
        hth += h * h.transpose();
        htz += h * z;
    }
    let chol = hth.cholesky().ok_or(SolveError::Singular)?;
    let x = chol.solve(&htz);
    let q = chol.inverse();
    let up = Vector3::new(p.x, p.y, p.z / (1.0 - WGS84_E2));
    let up = up.try_normalize(0.0).unwrap_or_else(Vector3::z);
    let east = Vector3::new(-p.y, p.x, 0.0)
        .try_normalize(0.0)
        .unwrap_or_else(Vector3::x);
    let north = up.cross(&east);
    let q_pos = q.fixed_view::<3, 3>(0, 0).into_owned();
    let qe = east.dot(&(q_pos * east));
    let qn = north.dot(&(q_pos * north));
    let v = VelocityFix {
        vel_ecef_m_s: x.xyz(),
        clock_drift_m_s: x.w,
        sigma_h_m_s: sigma_m_s * (0.5 * (qe + qn)).max(0.0).sqrt(),
    };
    if v.vel_ecef_m_s.iter().all(|c| c.is_finite()) && v.sigma_h_m_s.is_finite() {
        Ok(v)
    } else {
        Err(SolveError::Singular)
    }
}

/// HᵀH and Hᵀδ at state `x` (eq 2–5), accumulated row by row; the rows H_i
/// and residuals δ_i are kept in `rows`/`resid`.
fn normal_equations(
    meas: &[Measurement],
    x: &Vector4<f64>,
    rows: &mut [Vector4<f64>; MAX_SATS],
    resid: &mut [f64; MAX_SATS],
) -> (Matrix4<f64>, Vector4<f64>) {
    let p = x.xyz();
    let mut hth = Matrix4::zeros();
    let mut htd = Vector4::zeros();
    for ((m, row), r) in meas.iter().zip(rows.iter_mut()).zip(resid.iter_mut()) {
        let los = p - m.sat.pos_ecef_m;
        let range = los.norm();
        let (h, d) = if range > 0.0 {
            let inv = 1.0 / range;
            (
                Vector4::new(los.x * inv, los.y * inv, los.z * inv, 1.0),
                m.pseudorange_m - range - x.w, // eq 3
            )
        } else {
            (Vector4::new(0.0, 0.0, 0.0, 1.0), m.pseudorange_m - x.w)
        };
        // Upper triangle only; mirrored below.
        for c in 0..4 {
            for r in 0..=c {
                hth[(r, c)] += h[r] * h[c];
            }
        }
        htd += h * d;
        *row = h;
        *r = d;
    }
    for c in 0..4 {
        for r in 0..c {
            hth[(c, r)] = hth[(r, c)];
        }
    }
    (hth, htd)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::{Geodetic, LocalFrame};
    use crate::gnss::{Constellation, ConstellationConfig, Preset, SatState, pseudoranges};
    use crate::rng;

    fn sky(preset: Preset) -> (LocalFrame, Vec<SatState>) {
        let f = LocalFrame::new(Geodetic::from_deg(52.07, -0.63, 110.0));
        let cfg = ConstellationConfig {
            preset,
            sky_time_offset_s: Some(1234.0),
            ..ConstellationConfig::default()
        };
        let c = Constellation::new(&cfg, &f, &mut rng::seeded(1)).unwrap();
        let mut sats = Vec::new();
        c.visible(
            0.0,
            &f.enu_to_ecef(&Vector3::new(20.0, 30.0, 50.0)),
            &mut sats,
        );
        (f, sats)
    }

    /// `preset`'s sky seen from the test's truth (ENU (20, 30, 50) m) and its
    /// pseudoranges with clock bias `clock_m` and noise σ `sigma_m` (RNG seed `seed`).
    fn measured(
        preset: Preset,
        clock_m: f64,
        sigma_m: f64,
        seed: u64,
    ) -> (
        LocalFrame,
        Vec<SatState>,
        Vector3<f64>,
        Vec<crate::gnss::Measurement>,
    ) {
        let (f, sats) = sky(preset);
        let truth = f.enu_to_ecef(&Vector3::new(20.0, 30.0, 50.0));
        let mut meas = Vec::new();
        pseudoranges(
            &truth,
            clock_m,
            &sats,
            sigma_m,
            &mut rng::seeded(seed),
            &mut meas,
        );
        (f, sats, truth, meas)
    }

    #[test]
    fn recovers_a_known_velocity_from_noise_free_range_rates() {
        for preset in [Preset::Gps, Preset::Pseudolites] {
            let (f, sats, truth, meas) = measured(preset, 12_345.0, 0.0, 2);
            let fix = Receiver::new(1.0).solve(&meas).unwrap();
            let v_enu = Vector3::new(3.0, -1.5, 0.4);
            let v = f.rotate_to_ecef(&v_enu);
            let mut rates = Vec::new();
            crate::gnss::range_rates(
                &truth,
                &v,
                0.7,
                &sats,
                0.0,
                0,
                &mut rng::seeded(3),
                &mut rates,
            );
            let sol = solve_velocity(&fix, &meas, &rates, 0.1).unwrap();
            assert!(
                (f.rotate_to_enu(&sol.vel_ecef_m_s) - v_enu).norm() < 1e-9,
                "{preset:?}"
            );
            assert!((sol.clock_drift_m_s - 0.7).abs() < 1e-9);
            assert!(sol.sigma_h_m_s > 0.0 && sol.sigma_h_m_s < 1.0, "{sol:?}");
            // The noise's spread matches the reported σ (1 000 draws, ±15 %).
            let mut rng = rng::seeded(4);
            let (mut ss, n) = (0.0, 1000);
            for _ in 0..n {
                crate::gnss::range_rates(&truth, &v, 0.0, &sats, 0.1, 0, &mut rng, &mut rates);
                let e = f.rotate_to_enu(
                    &solve_velocity(&fix, &meas, &rates, 0.1)
                        .unwrap()
                        .vel_ecef_m_s,
                ) - v_enu;
                ss += 0.5 * (e.x * e.x + e.y * e.y);
            }
            let ratio = (ss / f64::from(n)).sqrt() / sol.sigma_h_m_s;
            assert!((ratio - 1.0).abs() < 0.15, "{preset:?}: {ratio}");
            assert!(solve_velocity(&fix, &meas, &rates[..3], 0.1).is_err());
        }
    }

    #[test]
    fn recovers_known_position_noise_free_cold_start() {
        for preset in [Preset::Gps, Preset::Pseudolites] {
            let (f, sats) = sky(preset);
            let truth = f.enu_to_ecef(&Vector3::new(20.0, 30.0, 50.0));
            let mut meas = Vec::new();
            pseudoranges(&truth, 12_345.0, &sats, 0.0, &mut rng::seeded(2), &mut meas);
            let mut rx = Receiver::new(1.0);
            let fix = rx.solve(&meas).unwrap();
            assert!((fix.pos_ecef_m - truth).norm() < 1e-6, "{preset:?} {fix:?}");
            assert!((fix.clock_bias_m - 12_345.0).abs() < 1e-6);
            assert!(fix.chi2 < 1e-9);
            assert!(fix.iterations <= MAX_ITERATIONS);
            assert!(fix.gdop >= fix.pdop && fix.pdop >= fix.hdop && fix.hdop > 0.0);
            let pdop2 = fix.hdop * fix.hdop + fix.vdop * fix.vdop;
            assert!((pdop2 - fix.pdop * fix.pdop).abs() < 1e-9);
            // Warm start from the fix: converges in one or two iterations.
            let fix2 = rx.solve(&meas).unwrap();
            assert!(fix2.iterations <= 2, "{}", fix2.iterations);
        }
    }

    #[test]
    fn chi2_mean_is_n_minus_4_under_noise() {
        let (f, sats) = sky(Preset::Gps);
        let truth = f.enu_to_ecef(&Vector3::new(20.0, 30.0, 50.0));
        let mut rng = rng::seeded(9);
        let mut rx = Receiver::new(1.0);
        let mut meas = Vec::new();
        let trials = 4000;
        let mut sum = 0.0;
        for _ in 0..trials {
            pseudoranges(&truth, 100.0, &sats, 1.0, &mut rng, &mut meas);
            let fix = rx.solve(&meas).unwrap();
            sum += fix.chi2;
            assert_eq!(fix.residuals().len(), sats.len());
        }
        let mean = sum / f64::from(trials);
        let dof = (sats.len() - 4) as f64;
        // Var χ²_k = 2k; the mean of 4000 has sd √(2k/4000) < 0.08 for k ≤ 12.
        assert!((mean - dof).abs() < 0.3, "mean {mean} dof {dof}");
    }

    #[test]
    fn post_fit_residuals_are_exact_and_sum_to_chi2() {
        for preset in [Preset::Gps, Preset::Pseudolites] {
            let (_, _, _, meas) = measured(preset, 50.0, 2.0, 4);
            let fix = Receiver::new(2.0).solve(&meas).unwrap();
            let mut sum = 0.0;
            for (m, r) in meas.iter().zip(fix.residuals()) {
                let exact =
                    m.pseudorange_m - (fix.pos_ecef_m - m.sat.pos_ecef_m).norm() - fix.clock_bias_m;
                assert!((exact - r).abs() < 1e-8, "{preset:?} {exact} {r}");
                sum += r * r;
            }
            assert!((sum / 4.0 - fix.chi2).abs() < 1e-9);
            assert!(fix.residuals_m[fix.sats..].iter().all(|&r| r == 0.0));
        }
    }

    #[test]
    fn garbage_never_gives_nan_and_warm_start_recovers_from_far_away() {
        let (f, sats) = sky(Preset::Gps);
        let mut rng = rng::seeded(11);
        let mut rx = Receiver::new(1.0);
        let mut meas = Vec::new();
        for _ in 0..200 {
            pseudoranges(&f.home_ecef(), 0.0, &sats, 0.0, &mut rng, &mut meas);
            for m in meas.iter_mut() {
                m.pseudorange_m = rng::uniform_in(&mut rng, -3.0e7, 3.0e7);
            }
            if let Ok(fix) = rx.solve(&meas) {
                assert!(fix.pos_ecef_m.iter().all(|v| v.is_finite()));
                assert!(fix.clock_bias_m.is_finite() && fix.chi2.is_finite());
                assert!(fix.gdop.is_finite());
            }
        }
        // After garbage, a good set solves again (warm start or cold fallback).
        let truth = f.enu_to_ecef(&Vector3::new(20.0, 30.0, 50.0));
        pseudoranges(&truth, 0.0, &sats, 0.0, &mut rng, &mut meas);
        let fix = rx.solve(&meas).unwrap();
        assert!((fix.pos_ecef_m - truth).norm() < 1e-6);
    }

    #[test]
    fn errors_for_too_few_and_degenerate() {
        let (f, sats) = sky(Preset::Gps);
        let truth = f.home_ecef();
        let mut meas = Vec::new();
        pseudoranges(&truth, 0.0, &sats[..3], 0.0, &mut rng::seeded(2), &mut meas);
        let mut rx = Receiver::new(1.0);
        assert_eq!(
            rx.solve(&meas),
            Err(SolveError::TooFewSatellites { have: 3 })
        );
        assert_eq!(rx.solve(&[]), Err(SolveError::TooFewSatellites { have: 0 }));
        // Four copies of one satellite: singular.
        let one = vec![sats[0]; 4];
        pseudoranges(&truth, 0.0, &one, 0.0, &mut rng::seeded(2), &mut meas);
        let e = rx.solve(&meas).unwrap_err();
        assert!(
            matches!(e, SolveError::Singular | SolveError::Diverged { .. }),
            "{e:?}"
        );
        // NaN measurement.
        pseudoranges(&truth, 0.0, &sats, 0.0, &mut rng::seeded(2), &mut meas);
        meas[1].pseudorange_m = f64::NAN;
        assert!(matches!(rx.solve(&meas), Err(SolveError::NonFinite { .. })));
    }
}
