//! The loosely coupled error-state Kalman filter: strapdown prediction per IMU
//! sample, GNSS and baro updates, the aiding switch, the ring buffers and the
//! rollback. See the module docs of [`crate::nav`] for the equations.

use super::config::NavConfig;
use super::ring::Ring;
use super::{BaroSample, GnssFix, ImuSample, NavError};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// Dimension of the error state δx = [δp(3), δv(3), δb_a(3), δb_baro(1), δε(3)].
pub const N_ERR: usize = 13;
/// Standard gravity, m/s² (ISO 80000-3; the MAVLink HIGHRES_IMU scale).
pub const G0_M_S2: f64 = 9.80665;
/// 13×13 covariance of the error state.
pub type Cov = SMatrix<f64, N_ERR, N_ERR>;

const IP: usize = 0; // δp, ENU m
const IV: usize = 3; // δv, ENU m/s
const IB: usize = 6; // δb_a, ENU m/s²
const IH: usize = 9; // δb_baro, m
const IE: usize = 10; // δε, the published attitude's error (roll, pitch, yaw), rad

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
    /// [`specific_force_and_jacobian`]).
    pub attitude_error_rad: Vector3<f64>,
    /// P: covariance of δx, ordered [δp, δv, δb_a, δb_baro, δε].
    pub cov: Cov,
}

impl NavState {
    fn zero() -> Self {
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

    /// 1σ of the position per ENU axis, m.
    pub fn pos_sigma_m(&self) -> Vector3<f64> {
        Vector3::new(self.cov[(0, 0)], self.cov[(1, 1)], self.cov[(2, 2)]).map(f64::sqrt)
    }

    /// 1σ of the velocity per ENU axis, m/s.
    pub fn vel_sigma_m_s(&self) -> Vector3<f64> {
        Vector3::new(self.cov[(3, 3)], self.cov[(4, 4)], self.cov[(5, 5)]).map(f64::sqrt)
    }

    /// 1σ of the accelerometer bias per ENU axis, m/s².
    pub fn accel_bias_sigma_m_s2(&self) -> Vector3<f64> {
        Vector3::new(self.cov[(6, 6)], self.cov[(7, 7)], self.cov[(8, 8)]).map(f64::sqrt)
    }

    /// 1σ of the published attitude's error (roll, pitch, yaw), rad.
    pub fn attitude_error_sigma_rad(&self) -> Vector3<f64> {
        Vector3::new(
            self.cov[(IE, IE)],
            self.cov[(IE + 1, IE + 1)],
            self.cov[(IE + 2, IE + 2)],
        )
        .map(f64::sqrt)
    }
}

/// A restorable copy of the filter (state + what the rollback needs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    state: NavState,
    /// Sequence number of the next raw sample after this snapshot.
    raw_seq: u64,
    /// p_ref of the ISA conversion, hPa (None before the first baro sample).
    p_ref_hpa: Option<f64>,
    /// Whether a GNSS update was applied just before this snapshot.
    gnss_applied: bool,
}

impl Snapshot {
    /// The filter state held.
    pub fn state(&self) -> &NavState {
        &self.state
    }

    /// Whether the GNSS fix of this epoch was applied to the state.
    pub fn gnss_applied(&self) -> bool {
        self.gnss_applied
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

/// What [`NavFilter::rollback_to`] did.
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

#[derive(Debug, Clone, Copy, PartialEq)]
enum Raw {
    Imu(ImuSample),
    Baro(BaroSample),
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct RawEntry {
    seq: u64,
    raw: Raw,
}

/// The companion's inertial reference (see [`crate::nav`]).
#[derive(Debug, Clone)]
pub struct NavFilter {
    cfg: NavConfig,
    x: NavState,
    initialised: bool,
    gnss_trusted: bool,
    /// The accelerometer bias and the attitude error are Schmidt "consider"
    /// states: kept at their values, no random walk, never corrected, their
    /// covariance still honest (issue 14).
    accel_bias_frozen: bool,
    p_ref_hpa: Option<f64>,
    next_seq: u64,
    gaps: u64,
    states: Ring<Snapshot>,
    raw: Ring<RawEntry>,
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

/// NED → ENU: x_e = y_n, y_e = x_n, z_e = −z_n.
pub fn ned_to_enu(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.y, v.x, -v.z)
}

/// ISA troposphere height above the level where the pressure is `p_ref_hpa`, m:
/// h = (1 − (p/p_ref)^(1/5.25588)) / 2.25577e−5 (ICAO Doc 7488, ISA
/// troposphere, lapse rate 6.5 K/km; constants as in the Bosch BMP280 note).
pub fn isa_height_m(pressure_hpa: f64, p_ref_hpa: f64) -> f64 {
    (1.0 - (pressure_hpa / p_ref_hpa).powf(1.0 / 5.25588)) / 2.25577e-5
}

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl NavFilter {
    /// A filter with both ring buffers allocated (the only allocation it makes).
    ///
    /// # Errors
    /// [`NavError::InvalidConfig`] if `cfg` does not validate.
    pub fn new(cfg: NavConfig) -> Result<Self, NavError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            x: NavState::zero(),
            initialised: false,
            gnss_trusted: true,
            accel_bias_frozen: false,
            p_ref_hpa: None,
            next_seq: 0,
            gaps: 0,
            states: Ring::new(cfg.state_capacity()),
            raw: Ring::new(cfg.raw_capacity()),
        })
    }

    /// The settings.
    pub fn config(&self) -> &NavConfig {
        &self.cfg
    }

    /// The current state, if initialised.
    pub fn state(&self) -> Option<&NavState> {
        self.initialised.then_some(&self.x)
    }

    /// Whether GNSS fixes are applied to the state.
    pub fn gnss_trusted(&self) -> bool {
        self.gnss_trusted
    }

    /// The aiding switch: when false, [`Self::update_gnss`] computes and returns
    /// the innovation and NIS against the prediction but leaves the state alone.
    pub fn set_gnss_trusted(&mut self, trusted: bool) {
        self.gnss_trusted = trusted;
    }

    /// Freeze (or release) the accelerometer bias. Frozen, b_a keeps its current
    /// value and the filter treats it as a Schmidt *consider* state (Schmidt 1966;
    /// Simon, *Optimal State Estimation*, 2006, §7.4): no random walk is added to
    /// P_bb and every update's gain rows for δb_a are zero, so no measurement
    /// (baro included) moves it, while its covariance and cross-covariances are
    /// still propagated and updated (Joseph form, valid for any gain), so the
    /// position σ keeps growing as ½·σ_b·t². Used unaided after a rollback: the
    /// bias stays at the pre-attack estimate (`docs/fallback.md`).
    pub fn set_accel_bias_frozen(&mut self, frozen: bool) {
        self.accel_bias_frozen = frozen;
    }

    /// Whether the accelerometer bias is frozen.
    pub fn accel_bias_frozen(&self) -> bool {
        self.accel_bias_frozen
    }

    /// IMU gaps seen since the last initialisation.
    pub fn gaps(&self) -> u64 {
        self.gaps
    }

    /// The reference pressure of the baro conversion, hPa, once captured.
    pub fn p_ref_hpa(&self) -> Option<f64> {
        self.p_ref_hpa
    }

    /// The state ring (one snapshot per GNSS epoch, oldest first).
    pub fn buffered_states(&self) -> impl DoubleEndedIterator<Item = &Snapshot> + '_ {
        self.states.iter()
    }

    /// Capacities of the (state, raw-sample) rings.
    pub fn buffer_capacities(&self) -> (usize, usize) {
        (self.states.capacity(), self.raw.capacity())
    }

    /// Number of raw samples (IMU + baro) buffered.
    pub fn buffered_raw(&self) -> usize {
        self.raw.len()
    }

    /// Back to uninitialised; buffers emptied (storage kept), aiding trusted.
    pub fn reset(&mut self) {
        self.x = NavState::zero();
        self.initialised = false;
        self.gnss_trusted = true;
        self.accel_bias_frozen = false;
        self.p_ref_hpa = None;
        self.gaps = 0;
        self.states.clear();
        self.raw.clear();
    }

    /// Initialises from the first fix (position, velocity if given) and, if
    /// given, a baro sample that captures p_ref (else the first later baro does).
    /// P₀ = diag(σ_p² from the fix, σ_v², σ_b², σ_baro², σ_ε²); b_a = 0, b_baro = 0,
    /// ε = 0.
    ///
    /// # Errors
    /// [`NavError::NonFinite`], [`NavError::InvalidAccuracy`],
    /// [`NavError::InvalidPressure`]; the filter is left as it was.
    pub fn initialise(&mut self, fix: &GnssFix, baro: Option<&BaroSample>) -> Result<(), NavError> {
        let r = self.gnss_r(fix)?;
        if let Some(b) = baro {
            check_baro(b)?;
        }
        self.reset();
        let mut cov = Cov::zeros();
        for i in 0..3 {
            cov[(IP + i, IP + i)] = r[i];
            cov[(IV + i, IV + i)] = match fix.vel_enu_m_s {
                Some(_) => r[3 + i],
                None => self.cfg.init_vel_sigma_m_s.powi(2),
            };
            cov[(IB + i, IB + i)] = self.cfg.init_accel_bias_sigma_m_s2.powi(2);
        }
        cov[(IH, IH)] = self.cfg.init_baro_bias_sigma_m.powi(2);
        let tilt = self
            .cfg
            .init_attitude_roll_pitch_sigma_deg
            .to_radians()
            .powi(2);
        cov[(IE, IE)] = tilt;
        cov[(IE + 1, IE + 1)] = tilt;
        cov[(IE + 2, IE + 2)] = self.cfg.init_attitude_yaw_sigma_deg.to_radians().powi(2);
        self.x = NavState {
            t_us: fix.t_us,
            pos_enu_m: fix.pos_enu_m,
            vel_enu_m_s: fix.vel_enu_m_s.unwrap_or_else(Vector3::zeros),
            accel_bias_enu_m_s2: Vector3::zeros(),
            baro_bias_m: 0.0,
            attitude_error_rad: Vector3::zeros(),
            cov,
        };
        self.p_ref_hpa = baro.map(|b| b.pressure_hpa);
        self.initialised = true;
        self.push_snapshot(true);
        Ok(())
    }

    /// A copy of the filter's state for [`Self::restore`].
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            state: self.x,
            raw_seq: self.next_seq,
            p_ref_hpa: self.p_ref_hpa,
            gnss_applied: false,
        }
    }

    /// Restores a snapshot's state (the buffers are kept as they are).
    pub fn restore(&mut self, snap: &Snapshot) {
        self.x = snap.state;
        self.p_ref_hpa = snap.p_ref_hpa;
        self.initialised = true;
    }

    /// The last buffered state at or before `t_us`.
    pub fn state_at_or_before(&self, t_us: u64) -> Option<&Snapshot> {
        self.states.iter().rev().find(|s| s.state.t_us <= t_us)
    }

    fn push_snapshot(&mut self, gnss_applied: bool) {
        let mut s = self.snapshot();
        s.gnss_applied = gnss_applied;
        self.states.push(s);
    }

    fn record(&mut self, raw: Raw) {
        self.raw.push(RawEntry {
            seq: self.next_seq,
            raw,
        });
        self.next_seq += 1;
    }

    /// Strapdown prediction to `s.t_us` with the sample's specific force held
    /// over (t_prev, t]:
    /// a = C·f − J·ε − b_a + g, p ← p + v·dt + ½a·dt², v ← v + a·dt,
    /// P ← ΦPΦᵀ + Q.
    ///
    /// # Errors
    /// [`NavError::NotInitialised`], [`NavError::NonFinite`],
    /// [`NavError::NotAfter`] (dt ≤ 0); the state is untouched on error.
    pub fn predict_imu(&mut self, s: &ImuSample) -> Result<ImuStep, NavError> {
        self.predict_imu_enu(s, &specific_force_and_jacobian(s))
    }

    /// [`Self::predict_imu`] with the sample's C·f and its attitude Jacobian
    /// already computed ([`specific_force_and_jacobian`] of `s`, which the
    /// caller shares with its shadows).
    ///
    /// # Errors
    /// As [`Self::predict_imu`].
    pub fn predict_imu_enu(
        &mut self,
        s: &ImuSample,
        fj: &(Vector3<f64>, Matrix3<f64>),
    ) -> Result<ImuStep, NavError> {
        if !self.initialised {
            return Err(NavError::NotInitialised);
        }
        check_imu(s)?;
        if s.t_us <= self.x.t_us {
            return Err(NavError::NotAfter {
                t_us: s.t_us,
                filter_us: self.x.t_us,
            });
        }
        self.record(Raw::Imu(*s));
        Ok(self.imu_step(s, fj))
    }

    /// The acceleration a = C·f − J·ε − b_a + g in ENU, m/s² (Groves §5.4.3
    /// with the Coriolis and transport-rate terms dropped: local flat frame;
    /// J·ε the estimated attitude error's share of C·f).
    pub fn accel_enu(&self, s: &ImuSample) -> Vector3<f64> {
        self.accel_from(&specific_force_and_jacobian(s))
    }

    fn accel_from(&self, (f_enu, j): &(Vector3<f64>, Matrix3<f64>)) -> Vector3<f64> {
        f_enu - j * self.x.attitude_error_rad - self.x.accel_bias_enu_m_s2
            + Vector3::new(0.0, 0.0, -G0_M_S2)
    }

    /// After coasting over a gap of `dt` s: the unseen manoeuvre
    /// ([`NavConfig::gap_accel_sigma_m_s2`]) widens δp and δv, and their
    /// correlation with every other state is dropped (the biases keep their
    /// estimate and σ).
    fn forget_motion(&mut self, dt: f64) {
        let a = self.cfg.gap_accel_sigma_m_s2;
        let (vp, vv) = ((0.5 * a * dt * dt).powi(2), (a * dt).powi(2));
        for i in IP..IV + 3 {
            for j in 0..N_ERR {
                if j != i {
                    self.x.cov[(i, j)] = 0.0;
                    self.x.cov[(j, i)] = 0.0;
                }
            }
            self.x.cov[(i, i)] += if i < IV { vp } else { vv };
        }
    }

    fn imu_step(&mut self, s: &ImuSample, fj: &(Vector3<f64>, Matrix3<f64>)) -> ImuStep {
        let dt = (s.t_us - self.x.t_us) as f64 / 1e6;
        let (step, j) = if dt > self.cfg.max_imu_dt_s {
            // No integration across a gap: coast at constant velocity (no force
            // integrated, so the attitude error has no lever on it).
            self.x.pos_enu_m += self.x.vel_enu_m_s * dt;
            self.gaps += 1;
            (ImuStep::Gap { dt_s: dt }, Matrix3::zeros())
        } else {
            let a = self.accel_from(fj);
            // Exact for a constant over the interval (the simulator's eq 8 ticks).
            self.x.pos_enu_m += self.x.vel_enu_m_s * dt + a * (0.5 * dt * dt);
            self.x.vel_enu_m_s += a * dt;
            (ImuStep::Integrated { dt_s: dt }, fj.1)
        };
        propagate_cov(&mut self.x.cov, dt, &self.cfg, self.accel_bias_frozen, &j);
        if matches!(step, ImuStep::Gap { .. }) {
            self.forget_motion(dt);
        }
        self.x.t_us = s.t_us;
        step
    }

    /// R = diag(σ_h², σ_h², σ_v², σ_vel² ×3) from the fix's accuracies, floored.
    fn gnss_r(&self, fix: &GnssFix) -> Result<SVector<f64, 6>, NavError> {
        if !finite3(&fix.pos_enu_m) {
            return Err(NavError::NonFinite {
                what: "gnss position",
            });
        }
        if let Some(v) = fix.vel_enu_m_s
            && !finite3(&v)
        {
            return Err(NavError::NonFinite {
                what: "gnss velocity",
            });
        }
        for (what, value) in [
            ("h_acc_m", fix.h_acc_m),
            ("v_acc_m", fix.v_acc_m),
            ("vel_acc_m_s", fix.vel_acc_m_s),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(NavError::InvalidAccuracy { what, value });
            }
        }
        let h = fix.h_acc_m.max(self.cfg.gnss_pos_floor_m).powi(2);
        let v = fix.v_acc_m.max(self.cfg.gnss_pos_floor_m).powi(2);
        let w = fix.vel_acc_m_s.max(self.cfg.gnss_vel_floor_m_s).powi(2);
        Ok(SVector::<f64, 6>::from([h, h, v, w, w, w]))
    }

    /// The innovation of `fix` against the current prediction, without touching
    /// the filter (the "predict-only" view the detector uses).
    ///
    /// # Errors
    /// [`NavError::NotInitialised`], [`NavError::NonFinite`],
    /// [`NavError::InvalidAccuracy`], [`NavError::SingularInnovation`].
    pub fn gnss_innovation(&self, fix: &GnssFix) -> Result<GnssReport, NavError> {
        if !self.initialised {
            return Err(NavError::NotInitialised);
        }
        let r = self.gnss_r(fix)?;
        let nu_p = fix.pos_enu_m - self.x.pos_enu_m;
        let rp = SVector::<f64, 3>::new(r[0], r[1], r[2]);
        let pos = innovation(&self.x.cov, &select::<3>(IP), &nu_p, &rp)?;
        let (vel, nis, dof) = match fix.vel_enu_m_s {
            Some(zv) => {
                let nu_v = zv - self.x.vel_enu_m_s;
                let rv = SVector::<f64, 3>::new(r[3], r[4], r[5]);
                let vel = innovation(&self.x.cov, &select::<3>(IV), &nu_v, &rv)?;
                let nu = SVector::<f64, 6>::from([nu_p.x, nu_p.y, nu_p.z, nu_v.x, nu_v.y, nu_v.z]);
                let joint = innovation(&self.x.cov, &select::<6>(IP), &nu, &r)?;
                (Some(vel), joint.nis, 6)
            }
            None => (None, pos.nis, 3),
        };
        Ok(GnssReport {
            t_us: fix.t_us,
            pos,
            vel,
            nis,
            dof,
            applied: false,
        })
    }

    /// GNSS update (loosely coupled, Groves §14.3.1): z = p_gnss − p (and
    /// v_gnss − v), H selects δp (δv), R from the accuracies; applied with the
    /// Joseph form and injected, then δx reset, only while GNSS is trusted.
    /// The innovation is always returned, and a snapshot is buffered.
    ///
    /// # Errors
    /// As [`Self::gnss_innovation`], plus [`NavError::Diverged`]; the state is
    /// untouched on error.
    pub fn update_gnss(&mut self, fix: &GnssFix) -> Result<GnssReport, NavError> {
        let mut rep = self.gnss_innovation(fix)?;
        if self.gnss_trusted {
            let r = self.gnss_r(fix)?;
            match fix.vel_enu_m_s {
                Some(zv) => {
                    let nu_p = fix.pos_enu_m - self.x.pos_enu_m;
                    let nu_v = zv - self.x.vel_enu_m_s;
                    let nu =
                        SVector::<f64, 6>::from([nu_p.x, nu_p.y, nu_p.z, nu_v.x, nu_v.y, nu_v.z]);
                    self.kalman_update::<6>(IP, &nu, &r)?;
                }
                None => {
                    let rp = SVector::<f64, 3>::new(r[0], r[1], r[2]);
                    self.kalman_update::<3>(IP, &rep.pos.nu, &rp)?;
                }
            }
            rep.applied = true;
        }
        self.push_snapshot(rep.applied);
        Ok(rep)
    }

    /// Horizontal GNSS velocity update (GPS_RAW_INT carries ground speed and
    /// course, no vertical rate): z = v_gnss,EN − v_EN, H = [0 | I₂ 0 | 0 | 0],
    /// R = σ² I₂ with σ = `sigma_m_s` floored by the config's GNSS velocity
    /// floor. Applied only while GNSS is trusted; no snapshot is pushed: call it
    /// before [`Self::update_gnss`] of the same fix, whose snapshot then holds
    /// both (a rollback drops them together). Returns the update's NIS.
    ///
    /// # Errors
    /// [`NavError::NotInitialised`], [`NavError::NonFinite`],
    /// [`NavError::InvalidAccuracy`], [`NavError::SingularInnovation`],
    /// [`NavError::Diverged`]; the state is untouched on error.
    pub fn update_gnss_velocity_h(
        &mut self,
        vel_en_m_s: [f64; 2],
        sigma_m_s: f64,
    ) -> Result<f64, NavError> {
        if !self.initialised {
            return Err(NavError::NotInitialised);
        }
        if !vel_en_m_s.iter().all(|v| v.is_finite()) {
            return Err(NavError::NonFinite {
                what: "gnss velocity",
            });
        }
        if !(sigma_m_s.is_finite() && sigma_m_s >= 0.0) {
            return Err(NavError::InvalidAccuracy {
                what: "vel_acc_m_s",
                value: sigma_m_s,
            });
        }
        let w = sigma_m_s.max(self.cfg.gnss_vel_floor_m_s).powi(2);
        let r = SVector::<f64, 2>::new(w, w);
        let nu = SVector::<f64, 2>::new(
            vel_en_m_s[0] - self.x.vel_enu_m_s.x,
            vel_en_m_s[1] - self.x.vel_enu_m_s.y,
        );
        let h = select::<2>(IV);
        let nis = innovation(&self.x.cov, &h, &nu, &r)?.nis;
        if self.gnss_trusted {
            self.kalman_update::<2>(IV, &nu, &r)?;
        }
        Ok(nis)
    }

    /// Baro update: z = h_baro − (p_up + b_baro), H = [0 0 1 | 0 | 0 | 1],
    /// R = σ_baro². The first sample without p_ref captures it and sets b_baro
    /// so that its innovation is zero.
    ///
    /// # Errors
    /// [`NavError::NotInitialised`], [`NavError::NonFinite`],
    /// [`NavError::InvalidPressure`], [`NavError::SingularInnovation`],
    /// [`NavError::Diverged`]; the state is untouched on error.
    pub fn update_baro(&mut self, b: &BaroSample) -> Result<BaroReport, NavError> {
        if !self.initialised {
            return Err(NavError::NotInitialised);
        }
        check_baro(b)?;
        // Untouched on error: the update and the injection change nothing unless
        // they succeed, and p_ref is captured only on the first, always good, step.
        let rep = self.baro_step(b)?;
        self.record(Raw::Baro(*b));
        Ok(rep)
    }

    fn baro_step(&mut self, b: &BaroSample) -> Result<BaroReport, NavError> {
        let Some(p_ref) = self.p_ref_hpa else {
            self.p_ref_hpa = Some(b.pressure_hpa);
            self.x.baro_bias_m = -self.x.pos_enu_m.z;
            return Ok(BaroReport {
                height_m: 0.0,
                innovation: Innovation {
                    nu: SVector::<f64, 1>::zeros(),
                    s: SMatrix::<f64, 1, 1>::new(
                        self.x.cov[(2, 2)] + self.x.cov[(IH, IH)] + 2.0 * self.x.cov[(2, IH)],
                    ),
                    nis: 0.0,
                },
            });
        };
        let h = isa_height_m(b.pressure_hpa, p_ref);
        let nu = h - (self.x.pos_enu_m.z + self.x.baro_bias_m);
        let r = self.cfg.baro_noise_m.powi(2);
        let s = self.scalar_update(&[(IP + 2, 1.0), (IH, 1.0)], nu, r)?;
        Ok(BaroReport {
            height_m: h,
            innovation: Innovation {
                nu: SVector::<f64, 1>::new(nu),
                s: SMatrix::<f64, 1, 1>::new(s),
                nis: nu * nu / s,
            },
        })
    }

    /// A scalar update z = hᵀx with a sparse h (index, coefficient): c = P h,
    /// s = hᵀ P h + r, k = c / s, and the Joseph form expanded for a scalar,
    /// (I − k hᵀ) P (I − k hᵀ)ᵀ + r k kᵀ = P − k cᵀ − c kᵀ + s k kᵀ
    /// (the same algebra as [`Self::kalman_update`], O(n²) instead of O(n³)).
    /// Returns s.
    fn scalar_update(&mut self, h: &[(usize, f64)], nu: f64, r: f64) -> Result<f64, NavError> {
        let p = &self.x.cov;
        let mut c = SVector::<f64, N_ERR>::zeros();
        for &(j, hj) in h {
            c += p.column(j) * hj;
        }
        let s = h.iter().map(|&(j, hj)| hj * c[j]).sum::<f64>() + r;
        if !(s.is_finite() && s > 0.0) {
            return Err(NavError::SingularInnovation);
        }
        let mut k = c / s;
        if self.accel_bias_frozen {
            k.fixed_rows_mut::<3>(IB).fill(0.0);
            k.fixed_rows_mut::<3>(IE).fill(0.0);
        }
        // pn = P − k cᵀ − c kᵀ + s k kᵀ, symmetrised ½(pn + pnᵀ), in
        // one pass and in the same floating-point order as the matrix expression
        // ((P − kcᵀ) − (kcᵀ)ᵀ) + (kkᵀ)s (bit for bit; no temporaries).
        let mut sym = Cov::zeros();
        for i in 0..N_ERR {
            for j in i..N_ERR {
                let pij = ((p[(i, j)] - k[i] * c[j]) - k[j] * c[i]) + (k[i] * k[j]) * s;
                let pji = ((p[(j, i)] - k[j] * c[i]) - k[i] * c[j]) + (k[j] * k[i]) * s;
                let v = (pij + pji) * 0.5;
                sym[(i, j)] = v;
                sym[(j, i)] = v;
            }
        }
        self.inject_symmetric(&(k * nu), &sym)?;
        Ok(s)
    }

    /// The update of M consecutive error states from `first` (H selects them):
    /// K = P Hᵀ S⁻¹, δx = K ν, P ← (I − KH) P (I − KH)ᵀ + K R Kᵀ (Joseph form,
    /// Groves §3.2.2; Solà §6.1), then injection x ← x ⊕ δx and reset δx = 0
    /// (Solà §6.2–6.3: the reset Jacobian is I for additive states, so P is
    /// unchanged by the reset). Nothing changes if the result is not finite.
    /// The Joseph form is evaluated expanded, as [`Self::scalar_update`] does:
    /// with C = P Hᵀ (M columns of P) and S = H P Hᵀ + R,
    /// (I − KH) P (I − KH)ᵀ + K R Kᵀ = P − K Cᵀ − C Kᵀ + K S Kᵀ for any K (so
    /// also with the frozen rows zeroed), the upper triangle computed and
    /// mirrored: O(n²M) instead of the O(n³) of two dense 13×13 products
    /// (tested against the dense expression,
    /// `expanded_joseph_equals_the_dense_form`).
    fn kalman_update<const M: usize>(
        &mut self,
        first: usize,
        nu: &SVector<f64, M>,
        r: &SVector<f64, M>,
    ) -> Result<(), NavError> {
        let p = &self.x.cov;
        let c: SMatrix<f64, N_ERR, M> = p.fixed_columns::<M>(first).into_owned();
        let s = c.fixed_rows::<M>(first).into_owned() + SMatrix::<f64, M, M>::from_diagonal(r);
        let chol = s.cholesky().ok_or(NavError::SingularInnovation)?;
        // Kᵀ = S⁻¹ Cᵀ (S symmetric).
        let mut k = chol.solve(&c.transpose()).transpose();
        if self.accel_bias_frozen {
            k.fixed_rows_mut::<3>(IB).fill(0.0);
            k.fixed_rows_mut::<3>(IE).fill(0.0);
        }
        let dx = k * nu;
        let ks = k * s;
        let mut sym = Cov::zeros();
        for i in 0..N_ERR {
            for j in i..N_ERR {
                let mut v = p[(i, j)];
                for m in 0..M {
                    v += ks[(i, m)] * k[(j, m)] - k[(i, m)] * c[(j, m)] - c[(i, m)] * k[(j, m)];
                }
                sym[(i, j)] = v;
                sym[(j, i)] = v;
            }
        }
        self.inject_symmetric(&dx, &sym)
    }

    /// x ← x ⊕ δx with P already symmetric, δx reset; refused if anything is not
    /// finite. Writes the state in place once
    /// everything new is known to be finite (no copy of the whole state).
    fn inject_symmetric(&mut self, dx: &SVector<f64, N_ERR>, cov: &Cov) -> Result<(), NavError> {
        let pos = self.x.pos_enu_m + dx.fixed_rows::<3>(IP);
        let vel = self.x.vel_enu_m_s + dx.fixed_rows::<3>(IV);
        let bias = self.x.accel_bias_enu_m_s2 + dx.fixed_rows::<3>(IB);
        let baro_bias = self.x.baro_bias_m + dx[IH];
        let attitude = self.x.attitude_error_rad + dx.fixed_rows::<3>(IE);
        let finite = finite3(&pos)
            && finite3(&vel)
            && finite3(&bias)
            && baro_bias.is_finite()
            && finite3(&attitude)
            && cov.as_slice().iter().all(|x| x.is_finite());
        if !finite {
            return Err(NavError::Diverged);
        }
        self.x.pos_enu_m = pos;
        self.x.vel_enu_m_s = vel;
        self.x.accel_bias_enu_m_s2 = bias;
        self.x.baro_bias_m = baro_bias;
        self.x.attitude_error_rad = attitude;
        self.x.cov = *cov;
        Ok(())
    }

    /// Rolls back to the last buffered state at or before `t_us`, drops every
    /// GNSS update after it, re-propagates the buffered IMU samples and re-applies
    /// the buffered baro samples up to now, and leaves GNSS untrusted (it never
    /// returns by itself; call [`Self::set_gnss_trusted`]). The buffered states
    /// after the one restored are rewritten with the re-propagated (unaided) ones,
    /// so a later rollback to a time in between still finds a state. The
    /// re-propagation uses the filter's current bias setting: call
    /// [`Self::set_accel_bias_frozen`] first to re-propagate (and go on) with the
    /// bias frozen at the restored state's estimate.
    ///
    /// # Errors
    /// [`NavError::NotInitialised`]; [`NavError::NoBufferedState`] when no
    /// buffered state can be re-propagated (its IMU samples were dropped).
    pub fn rollback_to(&mut self, t_us: u64) -> Result<Rollback, NavError> {
        if !self.initialised {
            return Err(NavError::NotInitialised);
        }
        let oldest_seq = self.raw.get(0).map_or(self.next_seq, |e| e.seq);
        let usable = |s: &Snapshot| s.raw_seq >= oldest_seq;
        let mut first_usable = None;
        let mut chosen = None;
        for (j, s) in self.states.iter().enumerate() {
            if !usable(s) {
                continue;
            }
            first_usable.get_or_insert(j);
            if s.state.t_us <= t_us {
                chosen = Some(j);
            } else {
                break;
            }
        }
        let (j0, limited) = match (chosen, first_usable) {
            (Some(j), _) => (j, false),
            (None, Some(j)) => (j, true),
            (None, None) => return Err(NavError::NoBufferedState),
        };
        let snap = *self.states.get(j0).ok_or(NavError::NoBufferedState)?;
        self.restore(&snap);
        self.gnss_trusted = false;
        let mut out = Rollback {
            requested_us: t_us,
            reached_us: snap.state.t_us,
            limited,
            replayed_imu: 0,
            replayed_baro: 0,
            dropped_gnss: 0,
        };
        let mut next_state = j0 + 1;
        let start = (snap.raw_seq - oldest_seq) as usize;
        for i in start..self.raw.len() {
            let Some(entry) = self.raw.get(i).copied() else {
                break;
            };
            next_state = self.rewrite_states(next_state, entry.seq, &mut out);
            match entry.raw {
                Raw::Imu(s) => {
                    self.imu_step(&s, &specific_force_and_jacobian(&s));
                    out.replayed_imu += 1;
                }
                Raw::Baro(b) => {
                    let saved = (self.x, self.p_ref_hpa);
                    if self.baro_step(&b).is_err() {
                        (self.x, self.p_ref_hpa) = saved;
                    }
                    out.replayed_baro += 1;
                }
            }
        }
        self.rewrite_states(next_state, self.next_seq, &mut out);
        Ok(out)
    }

    /// Overwrites buffered states from index `j` whose raw_seq ≤ `seq` with the
    /// current (re-propagated) state; returns the next index to rewrite.
    fn rewrite_states(&mut self, mut j: usize, seq: u64, out: &mut Rollback) -> usize {
        let x = self.x;
        let p_ref = self.p_ref_hpa;
        while let Some(s) = self.states.get_mut(j) {
            if s.raw_seq > seq {
                break;
            }
            if s.gnss_applied {
                out.dropped_gnss += 1;
            }
            s.state = x;
            s.p_ref_hpa = p_ref;
            s.gnss_applied = false;
            j += 1;
        }
        j
    }
}

fn check_imu(s: &ImuSample) -> Result<(), NavError> {
    if !finite3(&s.specific_force_frd_m_s2) {
        return Err(NavError::NonFinite {
            what: "specific force",
        });
    }
    if !(s.roll_rad.is_finite() && s.pitch_rad.is_finite() && s.yaw_rad.is_finite()) {
        return Err(NavError::NonFinite { what: "attitude" });
    }
    Ok(())
}

fn check_baro(b: &BaroSample) -> Result<(), NavError> {
    if !b.pressure_hpa.is_finite() {
        return Err(NavError::NonFinite { what: "pressure" });
    }
    if b.pressure_hpa <= 0.0 {
        return Err(NavError::InvalidPressure {
            hpa: b.pressure_hpa,
        });
    }
    Ok(())
}

/// H (M×13) selecting M consecutive error states from `first`.
fn select<const M: usize>(first: usize) -> SMatrix<f64, M, N_ERR> {
    let mut h = SMatrix::<f64, M, N_ERR>::zeros();
    for i in 0..M {
        h[(i, first + i)] = 1.0;
    }
    h
}

/// S = H P Hᵀ + R and NIS = νᵀ S⁻¹ ν (Groves §3.2.2 for S; the NIS test of
/// Bar-Shalom, Li & Kirubarajan 2001, §5.4).
fn innovation<const M: usize>(
    p: &Cov,
    h: &SMatrix<f64, M, N_ERR>,
    nu: &SVector<f64, M>,
    r: &SVector<f64, M>,
) -> Result<Innovation<M>, NavError> {
    let s = h * p * h.transpose() + SMatrix::<f64, M, M>::from_diagonal(r);
    let chol = s.cholesky().ok_or(NavError::SingularInnovation)?;
    let nis = nu.dot(&chol.solve(nu));
    if !nis.is_finite() {
        return Err(NavError::SingularInnovation);
    }
    Ok(Innovation { nu: *nu, s, nis })
}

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
fn propagate_cov(p: &mut Cov, dt: f64, cfg: &NavConfig, frozen: bool, j: &Matrix3<f64>) {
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
    let qv = cfg.velocity_random_walk_m_s_sqrt_s.powi(2);
    let (qb, qe) = if frozen {
        (0.0, 0.0)
    } else {
        (
            cfg.accel_bias_random_walk_m_s2_sqrt_s.powi(2),
            cfg.attitude_error_random_walk_deg_sqrt_s
                .to_radians()
                .powi(2),
        )
    };
    let qh = cfg.baro_bias_random_walk_m_sqrt_s.powi(2);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::sim::{self, FlightCfg};
    use crate::nav::tests as nav_tests;

    /// The expanded Joseph update of [`NavFilter::kalman_update`] against the
    /// dense (I − KH) P (I − KH)ᵀ + K R Kᵀ, on the correlated P of a seeded
    /// flight (60 s aided, GNSS with velocity), for the 3-, 2- and 6-dof
    /// updates, with the sensor errors free and frozen: P and δx agree to
    /// round-off (relative 1e-10 of the largest entry).
    #[test]
    fn expanded_joseph_equals_the_dense_form() {
        let mut cfg = FlightCfg::nominal(300);
        cfg.gnss_vel_m_s = Some(0.1);
        cfg.attitude_sigma_deg = (0.1, 1.0);
        let fl = sim::flight(5, &cfg);
        let mut f = NavFilter::new(NavConfig::default()).unwrap();
        nav_tests::init(&mut f, &fl);
        nav_tests::run(&mut f, &fl, true, true, |_, _, _| {});
        fn dense<const M: usize>(
            f: &NavFilter,
            first: usize,
            nu: &SVector<f64, M>,
            r: &SVector<f64, M>,
        ) -> (SVector<f64, N_ERR>, Cov) {
            let p = f.x.cov;
            let h = select::<M>(first);
            let rm = SMatrix::<f64, M, M>::from_diagonal(r);
            let s = h * p * h.transpose() + rm;
            let mut k = p * h.transpose() * s.try_inverse().unwrap();
            if f.accel_bias_frozen {
                k.fixed_rows_mut::<3>(IB).fill(0.0);
                k.fixed_rows_mut::<3>(IE).fill(0.0);
            }
            let ikh = Cov::identity() - k * h;
            (k * nu, ikh * p * ikh.transpose() + k * rm * k.transpose())
        }
        fn check(a: &NavFilter, b: &NavFilter, dx: &SVector<f64, N_ERR>, pn: &Cov, what: &str) {
            let scale = pn.amax();
            let dp = (b.x.cov - pn).amax();
            assert!(dp <= 1e-10 * scale, "{what}: P off by {dp} (scale {scale})");
            let moved = (b.x.pos_enu_m - a.x.pos_enu_m) - dx.fixed_rows::<3>(IP);
            let biased =
                (b.x.accel_bias_enu_m_s2 - a.x.accel_bias_enu_m_s2) - dx.fixed_rows::<3>(IB);
            let tilted = (b.x.attitude_error_rad - a.x.attitude_error_rad) - dx.fixed_rows::<3>(IE);
            for e in [moved, biased, tilted] {
                assert!(
                    e.amax() <= 1e-10 * dx.amax().max(1e-12),
                    "{what}: δx off by {}",
                    e.amax()
                );
            }
        }
        for frozen in [false, true] {
            f.set_accel_bias_frozen(frozen);
            let nu3 = SVector::<f64, 3>::new(1.5, -0.7, 2.0);
            let r3 = SVector::<f64, 3>::new(1.0, 1.0, 16.0);
            let (dx, pn) = dense::<3>(&f, IP, &nu3, &r3);
            let mut g = f.clone();
            g.kalman_update::<3>(IP, &nu3, &r3).unwrap();
            check(&f, &g, &dx, &pn, "3 dof");
            let nu2 = SVector::<f64, 2>::new(0.2, -0.1);
            let r2 = SVector::<f64, 2>::new(0.01, 0.01);
            let (dx, pn) = dense::<2>(&f, IV, &nu2, &r2);
            let mut g = f.clone();
            g.kalman_update::<2>(IV, &nu2, &r2).unwrap();
            check(&f, &g, &dx, &pn, "2 dof");
            let nu6 = SVector::<f64, 6>::from([1.0, -1.0, 0.5, 0.1, 0.2, -0.1]);
            let r6 = SVector::<f64, 6>::from([1.0, 1.0, 16.0, 0.01, 0.01, 0.01]);
            let (dx, pn) = dense::<6>(&f, IP, &nu6, &r6);
            let mut g = f.clone();
            g.kalman_update::<6>(IP, &nu6, &r6).unwrap();
            check(&f, &g, &dx, &pn, "6 dof");
        }
    }
}
