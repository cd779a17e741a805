//! The loosely coupled error-state Kalman filter: strapdown prediction per IMU
//! sample, GNSS and baro updates, the aiding switch, the ring buffers and the
//! rollback. See the module docs of [`crate::nav`] for the equations.

mod rollback;
#[cfg(test)]
mod tests;
mod update;

pub use update::isa_height_m;

use super::config::NavConfig;
use super::ring::Ring;
use super::state::{Cov, IB, IE, IH, IP, IV, ImuStep, N_ERR, NavState};
use super::strapdown::{
    G_ENU_M_S2, force_less_errors, integrate, propagate_cov, specific_force_and_jacobian,
};
use super::{BaroSample, GnssFix, ImuSample, NavError};
use nalgebra::{Matrix3, Vector3};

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
    /// covariance still honest ([`NavFilter::set_accel_bias_frozen`]).
    accel_bias_frozen: bool,
    p_ref_hpa: Option<f64>,
    next_seq: u64,
    gaps: u64,
    states: Ring<Snapshot>,
    raw: Ring<RawEntry>,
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
        force_less_errors(
            f_enu,
            j,
            &self.x.attitude_error_rad,
            &self.x.accel_bias_enu_m_s2,
        ) + G_ENU_M_S2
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
            integrate(&mut self.x.pos_enu_m, &mut self.x.vel_enu_m_s, &a, dt);
            (ImuStep::Integrated { dt_s: dt }, fj.1)
        };
        propagate_cov(&mut self.x.cov, dt, &self.cfg, self.accel_bias_frozen, &j);
        if matches!(step, ImuStep::Gap { .. }) {
            self.forget_motion(dt);
        }
        self.x.t_us = s.t_us;
        step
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
