//! The measurement updates: GNSS position (and velocity), the horizontal GNSS
//! velocity, the baro height, and the Joseph-form update and injection they share
//! (Groves §14.3.1, §3.2.2; Solà §6).

use super::{NavFilter, Raw, check_baro, finite3};
use crate::nav::state::{BaroReport, Cov, GnssReport, IB, IE, IH, IP, IV, Innovation, N_ERR};
use crate::nav::{BaroSample, GnssFix, NavError};
use nalgebra::{SMatrix, SVector};

/// ISA troposphere height above the level where the pressure is `p_ref_hpa`, m:
/// h = (1 − (p/p_ref)^(1/5.25588)) / 2.25577e−5 (ICAO Doc 7488, ISA
/// troposphere, lapse rate 6.5 K/km; constants as in the Bosch BMP280 note).
pub fn isa_height_m(pressure_hpa: f64, p_ref_hpa: f64) -> f64 {
    (1.0 - (pressure_hpa / p_ref_hpa).powf(1.0 / 5.25588)) / 2.25577e-5
}

impl NavFilter {
    /// R = diag(σ_h², σ_h², σ_v², σ_vel² ×3) from the fix's accuracies, floored.
    pub(super) fn gnss_r(&self, fix: &GnssFix) -> Result<SVector<f64, 6>, NavError> {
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

    pub(super) fn baro_step(&mut self, b: &BaroSample) -> Result<BaroReport, NavError> {
        let Some(p_ref) = self.p_ref_hpa else {
            self.p_ref_hpa = Some(b.pressure_hpa);
            self.x.baro_bias_m = -self.x.pos_enu_m.z;
            return Ok(BaroReport {
                height_m: 0.0,
                innovation: Innovation {
                    nu: SVector::<f64, 1>::zeros(),
                    s: SMatrix::<f64, 1, 1>::new(
                        self.x.cov[(IP + 2, IP + 2)]
                            + self.x.cov[(IH, IH)]
                            + 2.0 * self.x.cov[(IP + 2, IH)],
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
    pub(super) fn kalman_update<const M: usize>(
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
}

/// H (M×13) selecting M consecutive error states from `first`.
pub(super) fn select<const M: usize>(first: usize) -> SMatrix<f64, M, N_ERR> {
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
