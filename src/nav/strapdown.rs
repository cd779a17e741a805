//! Strapdown mechanisation and the process model (Groves §5.4, §14.2, §3.2.3;
//! see [`crate::nav`]): the published attitude's DCM, the rotated specific force
//! and its attitude Jacobian, the acceleration's error terms and the exact
//! integration over one sample, the process-noise densities, and the in-place
//! propagation of the filter's P. The filter and its unaided copies
//! ([`super::Shadow`]) share these functions, so both integrate with the same
//! floating-point operations.

use super::ImuSample;
use super::config::NavConfig;
use super::state::{Cov, IB, IE, IH, IP, IV, N_ERR};
use nalgebra::{Matrix3, Vector3};

/// Standard gravity, m/s² (ISO 80000-3; the MAVLink HIGHRES_IMU scale).
pub const G0_M_S2: f64 = 9.80665;

/// g_enu = (0, 0, −g₀), m/s²: the flat-frame gravity of the mechanisation.
pub(super) const G_ENU_M_S2: Vector3<f64> = Vector3::new(0.0, 0.0, -G0_M_S2);

/// `force` − J·ε − b_a, m/s²: a force in ENU less the estimated attitude error's
/// share (J of [`specific_force_and_jacobian`], ε the published attitude's error)
/// and the level-frame accelerometer bias. The filter's acceleration is this of
/// C·f, plus g ([`NavFilter`](super::NavFilter)); an unaided copy's is this of
/// C·f + g, which it also integrates alone as its manoeuvre ([`super::Shadow`]).
/// Floating-point addition does not associate, so each keeps its own place for g.
pub(super) fn force_less_errors(
    force: &Vector3<f64>,
    j: &Matrix3<f64>,
    attitude_error_rad: &Vector3<f64>,
    bias_m_s2: &Vector3<f64>,
) -> Vector3<f64> {
    force - j * attitude_error_rad - bias_m_s2
}

/// p ← p + v·dt + ½a·dt², v ← v + a·dt: exact for an acceleration `a`
/// constant over the interval `dt_s` (the simulator's eq 8 ticks).
pub(super) fn integrate(p: &mut Vector3<f64>, v: &mut Vector3<f64>, a: &Vector3<f64>, dt_s: f64) {
    *p += *v * dt_s + a * (0.5 * dt_s * dt_s);
    *v += a * dt_s;
}

/// The process-noise densities of the error model (Groves §3.2.3): the filter
/// and its unaided copies discretise these.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct NoiseDensities {
    /// q_v = VRW², the accelerometer's white noise, (m/s)²/s.
    pub qv: f64,
    /// q_b, the level-frame bias random walk, (m/s²)²/s.
    pub qb: f64,
    /// q_h, the baro bias random walk, m²/s.
    pub qh: f64,
    /// q_ε, the published attitude error's random walk, rad²/s.
    pub qe: f64,
}

impl NoiseDensities {
    /// The densities of `cfg`.
    pub(super) fn of(cfg: &NavConfig) -> Self {
        Self {
            qv: cfg.velocity_random_walk_m_s_sqrt_s.powi(2),
            qb: cfg.accel_bias_random_walk_m_s2_sqrt_s.powi(2),
            qh: cfg.baro_bias_random_walk_m_sqrt_s.powi(2),
            qe: cfg
                .attitude_error_random_walk_deg_sqrt_s
                .to_radians()
                .powi(2),
        }
    }
}

/// C_ned←frd = Rz(ψ)·Ry(θ)·Rx(φ), the Z-Y-X Euler DCM of MAVLink ATTITUDE
/// (Groves §2.2.2: Euler angles → coordinate transformation matrix).
pub fn dcm_ned_frd(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> Matrix3<f64> {
    let (sf, cf) = roll_rad.sin_cos();
    let (st, ct) = pitch_rad.sin_cos();
    let (sp, cp) = yaw_rad.sin_cos();
    Matrix3::new(
        ct * cp,
        sf * st * cp - cf * sp,
        cf * st * cp + sf * sp,
        ct * sp,
        sf * st * sp + cf * cp,
        cf * st * sp - sf * cp,
        -st,
        sf * ct,
        cf * ct,
    )
}

/// The sample's specific force in ENU, C·f (rotated by its ATTITUDE), m/s².
pub fn specific_force_enu(s: &ImuSample) -> Vector3<f64> {
    specific_force_and_jacobian(s).0
}

/// The sample's C·f in ENU (rotated by its published ATTITUDE), m/s², and its
/// Jacobian J with respect to the published Euler angles (φ, θ, ψ), columns
/// ∂(C·f)/∂φ, ∂/∂θ, ∂/∂ψ in ENU, m/s² per rad: the filter and its unaided copies
/// share both (one set of sines per sample). With C = Rz(ψ)·Ry(θ)·Rx(φ) and
/// dRx/dφ = [x̂×]·Rx, dRy/dθ = [ŷ×]·Ry, dRz/dψ = [ẑ×]·Rz (Groves §2.2.2), the
/// columns are Rz·Ry·(x̂ × Rx f), Rz·(ŷ × Ry·Rx f) and ẑ × C f. A published
/// attitude off by ε gives C·f + J·ε to first order (the second order is
/// ≈ ½ε²|f|: 1.5e-3 m/s² for a 1° yaw error under 10 m/s² of horizontal force).
pub fn specific_force_and_jacobian(s: &ImuSample) -> (Vector3<f64>, Matrix3<f64>) {
    let (sf, cf) = s.roll_rad.sin_cos();
    let (st, ct) = s.pitch_rad.sin_cos();
    let (sp, cp) = s.yaw_rad.sin_cos();
    let f = s.specific_force_frd_m_s2;
    let ry = |v: Vector3<f64>| Vector3::new(ct * v.x + st * v.z, v.y, ct * v.z - st * v.x);
    let rz = |v: Vector3<f64>| Vector3::new(cp * v.x - sp * v.y, sp * v.x + cp * v.y, v.z);
    let u1 = Vector3::new(f.x, cf * f.y - sf * f.z, sf * f.y + cf * f.z);
    let u2 = ry(u1);
    let u3 = rz(u2);
    let d_roll = rz(ry(Vector3::new(0.0, -u1.z, u1.y)));
    let d_pitch = rz(Vector3::new(u2.z, 0.0, -u2.x));
    let d_yaw = Vector3::new(-u3.y, u3.x, 0.0);
    (
        ned_to_enu(&u3),
        Matrix3::from_columns(&[
            ned_to_enu(&d_roll),
            ned_to_enu(&d_pitch),
            ned_to_enu(&d_yaw),
        ]),
    )
}

/// NED → ENU: x_e = y_n, y_e = x_n, z_e = −z_n (the one conversion,
/// [`driftguard_sitl::geo::enu_ned_vec`]).
pub use driftguard_sitl::geo::enu_ned_vec as ned_to_enu;

/// P ← Φ P Φᵀ + Q in place, exploiting the structure. The error dynamics
/// δp' = δv, δv' = −δb_a − J δε + w_v, δb_a' = w_b, δb_baro' = w_h, δε' = w_ε
/// (Groves §14.2.1 with Coriolis and gravity-gradient terms dropped; the
/// attitude-error coupling is Groves's −[C f ×] δψ written for Euler-angle
/// errors, J of [`specific_force_and_jacobian`], held over the sample) give a
/// nilpotent A (A³ = 0), so the exact transition is Φ = I + A dt + ½A²dt²:
/// per axis i, δp_i += dt δv_i − ½dt² (δb_i + J_i·δε), δv_i −= dt (δb_i + J_i·δε).
/// ΦP is three row operations per axis, (ΦP)Φᵀ the same on columns: ~600
/// flops instead of the 4400 of two dense 13×13 products.
/// Q per axis: the exact discretisation of white w_v with density q_v = VRW²
/// (Q_pp = q_v dt³/3, Q_pv = q_v dt²/2, Q_vv = q_v dt; Groves §3.2.3, Van
/// Loan 1978), Q_bb = q_b dt, Q_εε = q_ε dt; the bias and attitude noises'
/// second-order leakage into p, v (q_b dt³/3 …) is dropped as negligible
/// (≈ 1e-12 of Q_vv at 50 Hz). With `frozen` neither the bias nor the attitude
/// random walk is added (consider states).
pub(super) fn propagate_cov(p: &mut Cov, dt: f64, cfg: &NavConfig, frozen: bool, j: &Matrix3<f64>) {
    let h = 0.5 * dt * dt;
    for i in 0..3 {
        let (ip, iv, ib) = (IP + i, IV + i, IB + i);
        let (j0, j1, j2) = (j[(i, 0)], j[(i, 1)], j[(i, 2)]);
        for c in 0..N_ERR {
            let pv = p[(iv, c)];
            let pb = p[(ib, c)] + ((j0 * p[(IE, c)] + j1 * p[(IE + 1, c)]) + j2 * p[(IE + 2, c)]);
            p[(ip, c)] += dt * pv - h * pb;
            p[(iv, c)] = pv - dt * pb;
        }
    }
    for i in 0..3 {
        let (ip, iv, ib) = (IP + i, IV + i, IB + i);
        let (j0, j1, j2) = (j[(i, 0)], j[(i, 1)], j[(i, 2)]);
        for r in 0..N_ERR {
            let pv = p[(r, iv)];
            let pb = p[(r, ib)] + ((j0 * p[(r, IE)] + j1 * p[(r, IE + 1)]) + j2 * p[(r, IE + 2)]);
            p[(r, ip)] += dt * pv - h * pb;
            p[(r, iv)] = pv - dt * pb;
        }
    }
    let NoiseDensities { qv, qb, qh, qe } = NoiseDensities::of(cfg);
    let (qb, qe) = if frozen { (0.0, 0.0) } else { (qb, qe) };
    for i in 0..3 {
        let (ip, iv, ib) = (IP + i, IV + i, IB + i);
        p[(ip, ip)] += qv * dt * dt * dt / 3.0;
        p[(ip, iv)] += qv * h;
        p[(iv, ip)] += qv * h;
        p[(iv, iv)] += qv * dt;
        p[(ib, ib)] += qb * dt;
        p[(IE + i, IE + i)] += qe * dt;
    }
    p[(IH, IH)] += qh * dt;
}
