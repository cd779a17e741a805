//! GPS broadcast ephemeris → satellite position and clock, per IS-GPS-200
//! (Table 20-IV "Elements of Coordinate Systems" and §20.3.3.3.3.1).
//!
//! Role: the real-data path's S_i (eq 1) and satellite clock correction.
//! Invariants: Kepler's equation is iterated to |ΔE| < 1e-13 rad (≤ 30
//! iterations); t_k is wrapped into ±302,400 s (week crossovers); the clock
//! includes the relativistic term Δt_r = F·e·√A·sin E_k and, for
//! single-frequency L1 users, −T_GD.

use super::rinex::{GpsEphemeris, WEEK_S};
use nalgebra::Vector3;

/// WGS84 Earth gravitational constant μ, m³/s² (IS-GPS-200 value).
pub const GM_M3_S2: f64 = 3.986_005e14;
/// WGS84 Earth rotation rate Ω̇_e, rad/s (IS-GPS-200 value).
pub const OMEGA_E_RAD_S: f64 = 7.292_115_146_7e-5;
/// Relativistic constant F = −2√μ/c², s/√m (IS-GPS-200 §20.3.3.3.3.1).
pub const REL_F_S_PER_SQRT_M: f64 = -4.442_807_633e-10;

/// Satellite state from a broadcast ephemeris at one transmission time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SatPosClock {
    /// Antenna phase centre, ECEF metres at the transmission time.
    pub pos_ecef_m: Vector3<f64>,
    /// Δt_sv for L1 C/A: a_f0 + a_f1(t − t_oc) + a_f2(t − t_oc)² + Δt_r − T_GD, seconds.
    pub clock_s: f64,
}

/// Wrap a time difference into ±half a week.
fn wrap_week(dt_s: f64) -> f64 {
    if dt_s > WEEK_S / 2.0 {
        dt_s - WEEK_S
    } else if dt_s < -WEEK_S / 2.0 {
        dt_s + WEEK_S
    } else {
        dt_s
    }
}

/// Eccentric anomaly E_k from the mean anomaly M_k (Kepler's equation by
/// Newton iteration).
fn eccentric_anomaly(m_rad: f64, e: f64) -> f64 {
    let mut ek = m_rad;
    for _ in 0..30 {
        let d = (ek - e * ek.sin() - m_rad) / (1.0 - e * ek.cos());
        ek -= d;
        if d.abs() < 1e-13 {
            break;
        }
    }
    ek
}

impl GpsEphemeris {
    /// The satellite clock offset Δt_sv (L1 C/A, with relativity and T_GD)
    /// at GPS time `t_gps_s` (seconds since the GPS epoch).
    pub fn clock_s(&self, t_gps_s: f64) -> f64 {
        let a = self.sqrt_a_sqrt_m * self.sqrt_a_sqrt_m;
        let n = (GM_M3_S2 / (a * a * a)).sqrt() + self.delta_n_rad_s;
        let tk = wrap_week(t_gps_s - self.toe_gps_s());
        let ek = eccentric_anomaly(self.m0_rad + n * tk, self.e);
        let dt = wrap_week(t_gps_s - self.toc_gps_s);
        let rel = REL_F_S_PER_SQRT_M * self.e * self.sqrt_a_sqrt_m * ek.sin();
        self.af0_s + self.af1_s_per_s * dt + self.af2_s_per_s2 * dt * dt + rel - self.tgd_s
    }

    /// Satellite position (ECEF at the transmission instant) and clock at
    /// GPS time `t_gps_s`, IS-GPS-200 Table 20-IV.
    pub fn at(&self, t_gps_s: f64) -> SatPosClock {
        let a = self.sqrt_a_sqrt_m * self.sqrt_a_sqrt_m;
        let n0 = (GM_M3_S2 / (a * a * a)).sqrt();
        let tk = wrap_week(t_gps_s - self.toe_gps_s());
        let n = n0 + self.delta_n_rad_s;
        let mk = self.m0_rad + n * tk;
        let ek = eccentric_anomaly(mk, self.e);
        let (sin_e, cos_e) = ek.sin_cos();
        let nu = ((1.0 - self.e * self.e).sqrt() * sin_e).atan2(cos_e - self.e);
        let phi = nu + self.omega_rad;
        let (s2, c2) = (2.0 * phi).sin_cos();
        let du = self.cus_rad * s2 + self.cuc_rad * c2;
        let dr = self.crs_m * s2 + self.crc_m * c2;
        let di = self.cis_rad * s2 + self.cic_rad * c2;
        let u = phi + du;
        let r = a * (1.0 - self.e * cos_e) + dr;
        let i = self.i0_rad + di + self.idot_rad_s * tk;
        let (xp, yp) = (r * u.cos(), r * u.sin());
        let omega = self.omega0_rad + (self.omega_dot_rad_s - OMEGA_E_RAD_S) * tk
            - OMEGA_E_RAD_S * self.toe_sow_s;
        let (so, co) = omega.sin_cos();
        let (si, ci) = i.sin_cos();
        let pos = Vector3::new(xp * co - yp * ci * so, xp * so + yp * ci * co, yp * si);
        let dt = wrap_week(t_gps_s - self.toc_gps_s);
        let rel = REL_F_S_PER_SQRT_M * self.e * self.sqrt_a_sqrt_m * sin_e;
        SatPosClock {
            pos_ecef_m: pos,
            clock_s: self.af0_s + self.af1_s_per_s * dt + self.af2_s_per_s2 * dt * dt + rel
                - self.tgd_s,
        }
    }
}

/// Rotate an ECEF position by the Earth's rotation during the signal flight
/// time `tau_s` (Sagnac): the frame at transmission → the frame at reception.
pub fn earth_rotation(pos_ecef_m: &Vector3<f64>, tau_s: f64) -> Vector3<f64> {
    let (s, c) = (OMEGA_E_RAD_S * tau_s).sin_cos();
    Vector3::new(
        c * pos_ecef_m.x + s * pos_ecef_m.y,
        -s * pos_ecef_m.x + c * pos_ecef_m.y,
        pos_ecef_m.z,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kepler_solution_satisfies_the_equation() {
        for &(m, e) in &[(0.3, 0.01), (2.5, 0.2), (-1.0, 0.0)] {
            let ek = eccentric_anomaly(m, e);
            assert!((ek - e * ek.sin() - m).abs() < 1e-12);
        }
    }

    #[test]
    fn rotation_keeps_norm_and_moves_east_to_west() {
        let p = Vector3::new(2.0e7, 0.0, 1.0e7);
        let q = earth_rotation(&p, 0.07);
        assert!((q.norm() - p.norm()).abs() < 1e-6);
        // ω τ r ≈ 7.29e-5 · 0.07 · 2e7 ≈ 102 m, towards −y.
        assert!((q.y + 102.1).abs() < 0.5, "{q:?}");
    }
}
