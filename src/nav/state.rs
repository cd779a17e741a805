//! The filter's state and what its calls report: the nominal state with its
//! error covariance, the error-state layout, and the reports of the IMU, GNSS
//! and baro steps and of the rollback.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// Dimension of the error state δx = [δp(3), δv(3), δb_a(3), δb_baro(1), δε(3)].
pub const N_ERR: usize = 13;
/// 13×13 covariance of the error state.
pub type Cov = SMatrix<f64, N_ERR, N_ERR>;

// The error-state layout: the first index of each block of δx in P. Only
// `nav` names them; code outside reads P through [`NavState`]'s accessors.
/// δp, ENU m.
pub(super) const IP: usize = 0;
/// δv, ENU m/s.
pub(super) const IV: usize = 3;
/// δb_a, ENU m/s².
pub(super) const IB: usize = 6;
/// δb_baro, m.
pub(super) const IH: usize = 9;
/// δε, the published attitude's error (roll, pitch, yaw), rad.
pub(super) const IE: usize = 10;

/// The nominal state and its error covariance at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavState {
    /// Time of validity, µs (the last IMU stamp integrated, or the init fix).
    pub t_us: u64,
    /// p: position, local ENU m (origin = GNSS home).
    pub pos_enu_m: Vector3<f64>,
    /// v: velocity, ENU m/s.
    pub vel_enu_m_s: Vector3<f64>,
    /// b_a: accelerometer bias in the level ENU frame, m/s² (subtracted from C·f).
    pub accel_bias_enu_m_s2: Vector3<f64>,
    /// b_baro: baro height bias, m (h_baro = p_up + b_baro + noise).
    pub baro_bias_m: f64,
    /// ε: the error of the published attitude, (roll, pitch, yaw) published −
    /// true, rad (subtracted through the Jacobian of C·f, see
    /// [`super::specific_force_and_jacobian`]).
    pub attitude_error_rad: Vector3<f64>,
    /// P: covariance of δx, ordered [δp, δv, δb_a, δb_baro, δε].
    pub cov: Cov,
}

impl NavState {
    pub(super) fn zero() -> Self {
        Self {
            t_us: 0,
            pos_enu_m: Vector3::zeros(),
            vel_enu_m_s: Vector3::zeros(),
            accel_bias_enu_m_s2: Vector3::zeros(),
            baro_bias_m: 0.0,
            attitude_error_rad: Vector3::zeros(),
            cov: Cov::zeros(),
        }
    }

    /// The square roots of the three diagonal entries of P from `first`.
    fn sigma3(&self, first: usize) -> Vector3<f64> {
        Vector3::new(
            self.cov[(first, first)],
            self.cov[(first + 1, first + 1)],
            self.cov[(first + 2, first + 2)],
        )
        .map(f64::sqrt)
    }

    /// 1σ of the position per ENU axis, m.
    pub fn pos_sigma_m(&self) -> Vector3<f64> {
        self.sigma3(IP)
    }

    /// 1σ of the velocity per ENU axis, m/s.
    pub fn vel_sigma_m_s(&self) -> Vector3<f64> {
        self.sigma3(IV)
    }

    /// 1σ of the accelerometer bias per ENU axis, m/s².
    pub fn accel_bias_sigma_m_s2(&self) -> Vector3<f64> {
        self.sigma3(IB)
    }

    /// 1σ of the published attitude's error (roll, pitch, yaw), rad.
    pub fn attitude_error_sigma_rad(&self) -> Vector3<f64> {
        self.sigma3(IE)
    }

    /// P_ee + P_nn: the horizontal position variance, m².
    pub fn horizontal_pos_var_m2(&self) -> f64 {
        self.cov[(IP, IP)] + self.cov[(IP + 1, IP + 1)]
    }

    /// Per ENU axis (east, north, up), the 3×3 block of P over that axis's
    /// (δp, δv, δb_a), in that order: the states an unaided copy of the filter
    /// propagates per axis ([`super::Shadow`]).
    pub fn axis_pvb_covs(&self) -> [Matrix3<f64>; 3] {
        let mut blocks = [Matrix3::zeros(); 3];
        for (axis, c) in blocks.iter_mut().enumerate() {
            let idx = [IP + axis, IV + axis, IB + axis];
            for (r, &rr) in idx.iter().enumerate() {
                for (k, &cc) in idx.iter().enumerate() {
                    c[(r, k)] = self.cov[(rr, cc)];
                }
            }
        }
        blocks
    }

    /// P's entry for the baro bias, var(b_baro), m².
    pub fn baro_bias_var_m2(&self) -> f64 {
        self.cov[(IH, IH)]
    }
}

/// The innovation of an M-dimensional measurement against the prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation<const M: usize> {
    /// ν = z − H·x̂ (before any update).
    pub nu: SVector<f64, M>,
    /// S = H·P·Hᵀ + R.
    pub s: SMatrix<f64, M, M>,
    /// NIS = νᵀ S⁻¹ ν, χ²(M) under the model.
    pub nis: f64,
}

/// What one GNSS fix produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnssReport {
    /// The fix's stamp, µs.
    pub t_us: u64,
    /// Position innovation (3 dof), ENU m.
    pub pos: Innovation<3>,
    /// Velocity innovation (3 dof), ENU m/s, when the fix carried velocity.
    pub vel: Option<Innovation<3>>,
    /// Joint NIS of everything the fix measured (uses the p–v cross-covariance).
    pub nis: f64,
    /// Degrees of freedom of `nis` (3 or 6).
    pub dof: usize,
    /// True if the fix was applied to the state (GNSS trusted).
    pub applied: bool,
}

/// What one baro sample produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroReport {
    /// ISA height above the reference pressure, m.
    pub height_m: f64,
    /// Innovation (1 dof), m; zero for the sample that captured p_ref.
    pub innovation: Innovation<1>,
}

/// The outcome of one IMU sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ImuStep {
    /// Integrated over `dt_s`.
    Integrated {
        /// Interval integrated, s.
        dt_s: f64,
    },
    /// The interval exceeded `max_imu_dt_s`: the sample was not integrated; the
    /// state coasted at constant velocity and P grew by Φ and Q over the gap.
    Gap {
        /// The gap, s.
        dt_s: f64,
    },
}

/// What [`super::NavFilter::rollback_to`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rollback {
    /// The time asked for, µs.
    pub requested_us: u64,
    /// Time of the state actually restored, µs (≤ requested unless `limited`).
    pub reached_us: u64,
    /// True when the request was older than the buffers: the oldest usable
    /// state was restored instead.
    pub limited: bool,
    /// IMU samples re-propagated.
    pub replayed_imu: usize,
    /// Baro samples re-applied.
    pub replayed_baro: usize,
    /// GNSS updates after `reached_us` that were dropped.
    pub dropped_gnss: usize,
}
