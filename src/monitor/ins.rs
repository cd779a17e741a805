//! The `ins` consistency check: an aided [`NavFilter`] and N staggered unaided
//! shadows restarted from it ([`crate::nav::Shadow`]), the statistic of each fix
//! against them, and the rollback's filter side (`docs/nav.md`, "The `ins`
//! check").
//!
//! - `ins/samples.rs`: the IMU and baro samples between two fixes (bounded) and the
//!   check's status;
//! - `ins/config.rs`: its settings and the model's shadow design;
//! - `ins/statistic.rs`: s_t against the shadows, the velocity residuals' window, and
//!   the onset estimate.
//!
//! Each tick consumes the samples (the filter and every shadow predict through
//! them), decides the status, computes the statistic for the fix BEFORE it is
//! applied, restarts the shadows that are due, and then applies the fix while
//! GNSS is trusted. Nothing allocates on the tick (fixed arrays of
//! [`MAX_SHADOWS`]; the residual histories are allocated in [`InsCheck::new`]).

mod config;
mod samples;
mod statistic;
#[cfg(test)]
mod tests;

use std::collections::VecDeque;

use nalgebra::Vector3;

use super::inputs::GroundVelocity;
use crate::nav::{
    BaroSample, GnssFix, ImuStep, NavConfig, NavFilter, Shadow, specific_force_and_jacobian,
};
pub use config::{InsConfig, InsShadowDesign, MAX_SHADOWS, MAX_VELOCITY_WINDOW, ShadowCompare};
pub use samples::{InsStatus, MAX_SAMPLES_PER_TICK, SampleBuffer};
pub use statistic::RESIDUAL_HISTORY;
use statistic::{Part, VelocityWindow};

/// The `ins` consistency check (beyond the paper): an aided [`NavFilter`] and N
/// staggered unaided shadows restarted from it (the shadow-INS idea of Kujur et
/// al., NAVIGATION 2024; Zhang et al., IEEE Sensors J. 2022).
///
/// Each tick, before the fix is applied, the statistic is the RMS normalised
/// residual of the fix against a shadow, taken against the oldest (or the largest
/// over the) live shadows at least [`InsConfig::min_age_us`] old
/// ([`InsConfig::compare`]):
///
/// s_t = √max( (z_e² + z_n²)/2, (w_e² + w_n²)/2, (z_u² + z_b²)/2 ),
/// z_i² = r_i²/(P_pp,i + A_i + σ_g,i²), w_i² = u_i²/(P_vv,i + A'_i + σ_vel²),
/// z_b² = r_b²/S_b, r = p_gnss − p_shadow, u = v_gnss − v_shadow (the mean over
/// the last [`InsConfig::velocity_window`] fixes, with a fix velocity and
/// [`InsConfig::gnss_velocity`]), r_b = p_gnss,up − (h_baro − b_baro),
///
/// with P_pp, P_vv the shadow's grown variances, A, A' its attitude consider terms
/// ([`crate::nav::Shadow::attitude_position_var_m2`]) and
/// S_b = σ_baro²/n + var(b_baro) + σ_g,v². Nominal s_t ≈ 1; a drag of v m/s adds
/// v·age to r and v to u. The fix is applied to the aided filter only while GNSS
/// is trusted (until the monitor latched).
///
/// The rollback ([`InsCheck::roll_back`]): the filter's accelerometer bias is
/// frozen (a consider state, [`NavFilter::set_accel_bias_frozen`]), it returns to
/// its buffered state at the change point, drops every GNSS update after it and
/// re-propagates the buffered IMU and baro; from then on GNSS is excluded: no
/// later fix is applied whatever `trusted` says, with no timeout and no
/// covariance inflation, until [`InsCheck::resume_gnss`].
#[derive(Debug, Clone)]
pub struct InsCheck {
    cfg: InsConfig,
    /// N: the shadows in use, [`InsConfig::shadows`].
    n_shadows: usize,
    filter: NavFilter,
    shadows: [Shadow; MAX_SHADOWS],
    /// Per shadow, the velocity residuals of its last fixes.
    velocity: [VelocityWindow; MAX_SHADOWS],
    aided_since_us: Option<u64>,
    last_imu_us: Option<u64>,
    /// The stream's first sample (since the last reset).
    first_imu_us: Option<u64>,
    /// Stamps of the last IMU samples (a ring), for the measured rate.
    recent_us: [u64; 64],
    recent_len: usize,
    recent_head: usize,
    /// Baro heights of this tick (sum, count), m, against the filter's p_ref.
    baro_sum_m: f64,
    baro_n: u32,
    pending_baro: Option<BaroSample>,
    status: InsStatus,
    /// The IMU stream itself is usable (present, fresh, at the rate, the shadows
    /// fed): the status without "not aligned yet" ([`InsCheck::imu_stream_usable`]).
    stream_usable: bool,
    statistic: Option<f64>,
    errors: u64,
    /// Set by a rollback, cleared only by [`InsCheck::resume_gnss`]: no fix is applied.
    gnss_excluded: bool,
    /// GNSS updates applied to the filter (the tests' witness that none is after
    /// the rollback).
    gnss_applied: u64,
    /// Per shadow, its residuals r = p_gnss − p_shadow since its restart, each
    /// divided by the GNSS σ of its axis, with the fix time (bounded: the
    /// newest [`RESIDUAL_HISTORY`]); for [`InsCheck::onset_estimate_us`].
    history: Vec<VecDeque<(u64, [f64; 3])>>,
    /// The shadow the last statistic was taken against.
    compared: Option<usize>,
    /// Which of that statistic's parts is the larger.
    compared_part: Part,
}

/// A fix's horizontal velocity, east and north, m/s, with its 1σ per axis, m/s.
type FixVelocity = ([f64; 2], f64);

impl InsCheck {
    /// A check with these settings.
    ///
    /// # Errors
    /// [`crate::nav::NavError::InvalidConfig`] for an invalid navigation config.
    pub fn new(cfg: InsConfig, nav: NavConfig) -> Result<Self, crate::nav::NavError> {
        Ok(Self {
            cfg,
            n_shadows: cfg.shadows(),
            filter: NavFilter::new(nav)?,
            shadows: [Shadow::DEAD; MAX_SHADOWS],
            velocity: [VelocityWindow::EMPTY; MAX_SHADOWS],
            aided_since_us: None,
            last_imu_us: None,
            first_imu_us: None,
            recent_us: [0; 64],
            recent_len: 0,
            recent_head: 0,
            baro_sum_m: 0.0,
            baro_n: 0,
            pending_baro: None,
            status: InsStatus::Unavailable("no IMU yet"),
            stream_usable: false,
            statistic: None,
            errors: 0,
            gnss_excluded: false,
            gnss_applied: 0,
            history: (0..MAX_SHADOWS)
                .map(|_| VecDeque::with_capacity(RESIDUAL_HISTORY))
                .collect(),
            compared: None,
            compared_part: Part::Horizontal,
        })
    }

    /// The status after the last tick.
    #[must_use]
    pub fn status(&self) -> InsStatus {
        self.status
    }

    /// Whether the last tick's IMU stream was usable: samples present, fresh and
    /// at the calibrated rate, the shadows fed over their life. Unlike
    /// [`InsCheck::status`] it holds while the check is only aligning (no shadow
    /// old enough yet): the stream is there and the check will run on it.
    #[must_use]
    pub fn imu_stream_usable(&self) -> bool {
        self.stream_usable
    }

    /// The statistic of the last tick (None while unavailable).
    #[must_use]
    pub fn statistic(&self) -> Option<f64> {
        self.statistic
    }

    /// The aided filter.
    #[must_use]
    pub fn filter(&self) -> &NavFilter {
        &self.filter
    }

    /// Filter calls refused (non-finite inputs, samples out of order).
    #[must_use]
    pub fn errors(&self) -> u64 {
        self.errors
    }

    /// Back to the start of a flight.
    pub fn reset(&mut self) {
        self.filter.reset();
        self.shadows = [Shadow::DEAD; MAX_SHADOWS];
        self.velocity = [VelocityWindow::EMPTY; MAX_SHADOWS];
        self.aided_since_us = None;
        self.last_imu_us = None;
        self.first_imu_us = None;
        self.recent_len = 0;
        self.recent_head = 0;
        self.baro_sum_m = 0.0;
        self.baro_n = 0;
        self.pending_baro = None;
        self.status = InsStatus::Unavailable("no IMU yet");
        self.stream_usable = false;
        self.statistic = None;
        self.gnss_excluded = false;
        self.gnss_applied = 0;
        self.history.iter_mut().for_each(VecDeque::clear);
        self.compared = None;
        self.compared_part = Part::Horizontal;
    }

    /// Which part of the last statistic was the larger: `horizontal`, `velocity`
    /// or `vertical` (a witness for the design aids).
    #[must_use]
    pub fn compared_part(&self) -> &'static str {
        match self.compared_part {
            Part::Horizontal => "horizontal",
            Part::Velocity => "velocity",
            Part::Vertical => "vertical",
        }
    }

    /// Roll the filter back to its state at or before `t_us`: freeze
    /// the accelerometer bias at that state's (pre-attack) estimate, drop every
    /// GNSS update after it, re-propagate the buffered IMU and baro to now, and
    /// exclude GNSS from then on (see the type's docs). A request older than the
    /// buffer rolls back as far as it reaches (`Rollback::limited`).
    ///
    /// # Errors
    /// [`crate::nav::NavError::NotInitialised`] or
    /// [`crate::nav::NavError::NoBufferedState`]; the filter is then unchanged and
    /// GNSS not excluded.
    pub fn roll_back(&mut self, t_us: u64) -> Result<crate::nav::Rollback, crate::nav::NavError> {
        let was_frozen = self.filter.accel_bias_frozen();
        self.filter.set_accel_bias_frozen(true);
        match self.filter.rollback_to(t_us) {
            Ok(r) => {
                self.gnss_excluded = true;
                Ok(r)
            }
            Err(e) => {
                self.filter.set_accel_bias_frozen(was_frozen);
                Err(e)
            }
        }
    }

    /// Re-admit GNSS after a rollback (the explicit command; nothing else does):
    /// the bias is released and the next trusted fix is applied.
    pub fn resume_gnss(&mut self) {
        self.gnss_excluded = false;
        self.filter.set_accel_bias_frozen(false);
    }

    /// True from a rollback until [`Self::resume_gnss`].
    #[must_use]
    pub fn gnss_excluded(&self) -> bool {
        self.gnss_excluded
    }

    /// GNSS updates applied to the filter since the start of the flight.
    #[must_use]
    pub fn gnss_applied(&self) -> u64 {
        self.gnss_applied
    }

    /// The filter's estimate at `now_us` (carried from its last IMU stamp by its
    /// velocity, at most 0.5 s), with its 1σ per ENU axis; None before it starts.
    #[must_use]
    pub fn estimate(&self, now_us: u64) -> Option<super::decision::ExtNavEstimate> {
        let x = self.filter.state()?;
        let age_s = now_us.saturating_sub(x.t_us) as f64 * 1e-6;
        let p = x.pos_enu_m + x.vel_enu_m_s * age_s.min(0.5);
        let e = super::decision::ExtNavEstimate {
            t_us: now_us,
            pos_enu_m: [p.x, p.y, p.z],
            vel_enu_m_s: [x.vel_enu_m_s.x, x.vel_enu_m_s.y, x.vel_enu_m_s.z],
            pos_sigma_m: {
                let s = x.pos_sigma_m();
                [s.x, s.y, s.z]
            },
            vel_sigma_m_s: {
                let s = x.vel_sigma_m_s();
                [s.x, s.y, s.z]
            },
        };
        let finite = e
            .pos_enu_m
            .iter()
            .chain(&e.vel_enu_m_s)
            .chain(&e.pos_sigma_m)
            .chain(&e.vel_sigma_m_s)
            .all(|v| v.is_finite());
        finite.then_some(e)
    }

    /// The filter's horizontal 1σ, √(P_ee + P_nn), m (None before it starts).
    #[must_use]
    pub fn horizontal_sigma_m(&self) -> Option<f64> {
        let x = self.filter.state()?;
        Some(x.horizontal_pos_var_m2().sqrt())
    }

    fn note_imu(&mut self, t_us: u64) {
        self.recent_us[self.recent_head] = t_us;
        self.recent_head = (self.recent_head + 1) % self.recent_us.len();
        self.recent_len = (self.recent_len + 1).min(self.recent_us.len());
        self.last_imu_us = Some(t_us);
        self.first_imu_us.get_or_insert(t_us);
    }

    fn samples_in_last_second(&self, now_us: u64) -> u32 {
        let from = now_us.saturating_sub(1_000_000);
        self.recent_us[..self.recent_len]
            .iter()
            .filter(|&&t| t > from && t <= now_us)
            .count() as u32
    }

    /// Consume the samples, then (with a finite fix) compute the statistic and
    /// apply the fix while `trusted`. Returns the statistic when available.
    pub fn tick(
        &mut self,
        now_us: u64,
        fix_enu_m: Option<&Vector3<f64>>,
        fix_vel: Option<&GroundVelocity>,
        trusted: bool,
        samples: &mut SampleBuffer,
    ) -> Option<f64> {
        self.statistic = None;
        self.baro_sum_m = 0.0;
        self.baro_n = 0;
        self.consume_imu(samples);
        self.consume_baro(samples);
        self.status = self.availability(now_us);
        self.stream_usable = self.stream_ok(now_us);
        let p = fix_enu_m.filter(|p| p.iter().all(|x| x.is_finite()))?;
        let fix = GnssFix {
            t_us: now_us,
            pos_enu_m: *p,
            vel_enu_m_s: None,
            h_acc_m: self.cfg.aiding_sigma_h_m,
            v_acc_m: self.cfg.aiding_sigma_v_m,
            vel_acc_m_s: 1.0,
        };
        if self.filter.state().is_none() {
            self.initialise(now_us, &fix);
            return None;
        }
        let vel = self.fix_velocity(fix_vel);
        if let Some(v) = vel {
            self.push_velocity_residuals(v);
        }
        if self.status.is_available() {
            self.compute_statistic(p, vel.is_some());
        }
        self.record_residuals(now_us, p);
        // The shadows restart from the aided state before this fix is applied
        // (their reference is then the inertial prediction, never this fix).
        self.restart_due_shadows(now_us);
        self.apply_fix(&fix, vel, trusted);
        self.statistic
    }

    /// Predict the queued IMU samples through the aided filter and every shadow;
    /// a sample not after the last one, or one the filter refuses, is counted and
    /// dropped.
    fn consume_imu(&mut self, samples: &mut SampleBuffer) {
        let nav = *self.filter.config();
        let n = self.n_shadows;
        for s in samples.drain_imu() {
            let fresh = self.last_imu_us.is_none_or(|t| s.t_us > t);
            if !fresh {
                self.errors += 1;
                continue;
            }
            self.note_imu(s.t_us);
            if self.filter.state().is_none() {
                continue;
            }
            let fj = specific_force_and_jacobian(&s);
            match self.filter.predict_imu_enu(&s, &fj) {
                Err(_) => {
                    self.errors += 1;
                    continue;
                }
                // The aided filter coasted over a gap at constant velocity, so
                // its velocity and bias are no reference until GNSS has aided it
                // for `align_us` again: the check re-aligns (the shadows, dead
                // from the gap on, restart only then). A shadow restarted at once
                // would copy the coasted velocity, and its velocity part, compared
                // from 1 s, would alarm after a link cut (`tests/link_quality.rs`).
                Ok(ImuStep::Gap { .. }) => {
                    self.aided_since_us = Some(s.t_us);
                }
                Ok(_) => {}
            }
            // The heading in ENU (θ = π/2 − ψ): cos θ = sin ψ, sin θ = cos ψ.
            let (sy, cy) = s.yaw_rad.sin_cos();
            for sh in &mut self.shadows[..n] {
                sh.predict(&s, &fj, (sy, cy), &nav);
            }
        }
    }

    /// Update the aided filter with the queued baro samples and keep their ISA
    /// heights for the statistic's vertical part (before the filter starts, the
    /// last one waits for the initialisation).
    fn consume_baro(&mut self, samples: &mut SampleBuffer) {
        for b in samples.drain_baro() {
            if self.filter.state().is_none() {
                self.pending_baro = Some(b);
                continue;
            }
            match self.filter.update_baro(&b) {
                Ok(rep) => {
                    // The ISA height against p_ref (0 on the sample that sets it).
                    self.baro_sum_m += rep.height_m;
                    self.baro_n += 1;
                }
                Err(_) => self.errors += 1,
            }
        }
    }

    /// Initialise the filter on the first fix that comes with a live IMU (with the
    /// baro sample waiting, if any); the alignment starts then.
    fn initialise(&mut self, now_us: u64, fix: &GnssFix) {
        if self.last_imu_us.is_some() {
            let baro = self.pending_baro.take();
            if self.filter.initialise(fix, baro.as_ref()).is_err() {
                self.errors += 1;
            } else {
                self.aided_since_us = Some(now_us);
            }
        }
        self.status = self.availability(now_us);
    }

    /// The fix's horizontal velocity with its σ floored by
    /// [`InsConfig::gnss_sigma_vel_m_s`] (the floor when the fix gives none);
    /// None when the design does not use it or it is not finite.
    fn fix_velocity(&self, fix_vel: Option<&GroundVelocity>) -> Option<FixVelocity> {
        fix_vel
            .filter(|_| self.cfg.gnss_velocity)
            .filter(|v| v.en_m_s.iter().all(|x| x.is_finite()))
            .map(|v| {
                let s = v
                    .sigma_m_s
                    .filter(|s| s.is_finite())
                    .map_or(self.cfg.gnss_sigma_vel_m_s, |s| {
                        s.max(self.cfg.gnss_sigma_vel_m_s)
                    });
                (v.en_m_s, s)
            })
    }

    /// Keep this fix's velocity residual against every live shadow.
    fn push_velocity_residuals(&mut self, (v, sigma): FixVelocity) {
        let m = self.cfg.velocity_window;
        let n = self.n_shadows;
        for (sh, window) in self.shadows[..n].iter().zip(&mut self.velocity) {
            if sh.is_live() {
                let own = sh.vel_enu_m_s();
                window.push([v[0] - own[0], v[1] - own[1]], sigma, m);
            }
        }
    }

    /// Every live shadow's residual against this fix, for the onset estimate.
    fn record_residuals(&mut self, now_us: u64, p: &Vector3<f64>) {
        let sig = [
            self.cfg.gnss_sigma_h_m,
            self.cfg.gnss_sigma_h_m,
            self.cfg.gnss_sigma_v_m,
        ];
        let n = self.n_shadows;
        for (sh, h) in self.shadows[..n].iter().zip(&mut self.history) {
            if sh.is_live() {
                if h.len() >= RESIDUAL_HISTORY {
                    h.pop_front();
                }
                let r = p - sh.pos_enu_m();
                h.push_back((now_us, [r.x / sig[0], r.y / sig[1], r.z / sig[2]]));
            }
        }
    }

    /// Restart from the aided state each shadow that is due (dead, or W old),
    /// once the filter is aligned: no shadow starts before the aided filter has
    /// been aided for `align_us` (its bias and velocity converged), and shadow i
    /// a stagger W/N after shadow i − 1.
    fn restart_due_shadows(&mut self, now_us: u64) {
        let n = self.n_shadows;
        let w = self.cfg.window_us;
        let stagger = w / n as u64;
        let t_f = self.filter.state().map_or(now_us, |x| x.t_us);
        let aided_for = self.aided_since_us.map_or(0, |a| t_f.saturating_sub(a));
        let slots = self.shadows[..n]
            .iter_mut()
            .zip(&mut self.velocity)
            .zip(&mut self.history);
        for (i, ((sh, window), history)) in slots.enumerate() {
            let due = !sh.is_live() || t_f.saturating_sub(sh.start_us()) >= w;
            let start_ok = aided_for >= self.cfg.align_us + i as u64 * stagger;
            if due && start_ok {
                *sh = Shadow::restart(&self.filter);
                *window = VelocityWindow::EMPTY;
                history.clear();
            }
        }
    }

    /// Apply the fix (its velocity first, in the same snapshot) to the aided
    /// filter while GNSS is trusted and not excluded by a rollback.
    fn apply_fix(&mut self, fix: &GnssFix, vel: Option<FixVelocity>, trusted: bool) {
        self.filter.set_gnss_trusted(trusted && !self.gnss_excluded);
        if let Some((v, sigma)) = vel
            && self.filter.update_gnss_velocity_h(v, sigma).is_err()
        {
            self.errors += 1;
        }
        match self.filter.update_gnss(fix) {
            Ok(r) if r.applied => self.gnss_applied += 1,
            Ok(_) => {}
            Err(_) => self.errors += 1,
        }
    }

    /// The stream alone: a sample within the staleness limit and the rate over
    /// the last second (over the stream's first second, over what it has lived:
    /// a stream that just began is not "too slow").
    fn stream_ok(&self, now_us: u64) -> bool {
        let (Some(first), Some(last)) = (self.first_imu_us, self.last_imu_us) else {
            return false;
        };
        if now_us.saturating_sub(last) > self.cfg.stale_us {
            return false;
        }
        let lived_us = now_us.saturating_sub(first).min(1_000_000);
        let need = u64::from(self.cfg.min_rate_hz) * lived_us / 1_000_000;
        u64::from(self.samples_in_last_second(now_us)) >= need
    }

    fn availability(&self, now_us: u64) -> InsStatus {
        let Some(last) = self.last_imu_us else {
            return InsStatus::Unavailable("no IMU yet");
        };
        if now_us.saturating_sub(last) > self.cfg.stale_us {
            return InsStatus::Unavailable("IMU stale (> 0.5 s)");
        }
        if self.samples_in_last_second(now_us) < self.cfg.min_rate_hz {
            return InsStatus::Unavailable(
                "IMU too slow (below the required rate over the last second)",
            );
        }
        match self.aided_since_us {
            Some(a) if now_us.saturating_sub(a) >= self.cfg.align_us => InsStatus::Available,
            _ => InsStatus::Unavailable("not aligned"),
        }
    }
}
