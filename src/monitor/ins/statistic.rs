//! The statistic s_t of a fix against the shadows ([`InsCheck`]'s docs give the
//! formula), the window of velocity residuals it averages, and the onset
//! estimate fitted to the compared shadow's residuals.

use nalgebra::Vector3;

use super::{InsCheck, InsStatus, MAX_VELOCITY_WINDOW, ShadowCompare};
use crate::nav::Shadow;

/// Residuals kept per shadow: 51 s at 10 Hz, 102 s at 5 Hz (a shadow lives W).
pub const RESIDUAL_HISTORY: usize = 512;

/// Which part of the statistic is the larger ([`InsCheck`]'s s_t).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Part {
    /// The horizontal position residual.
    Horizontal,
    /// The horizontal velocity residual (GNSS velocity against the shadow's).
    Velocity,
    /// The GNSS height against the shadow and the baro.
    Vertical,
}

/// A shadow's velocity residuals (GNSS − shadow, east and north, m/s) of its
/// last fixes, with their GNSS variances: `len` of them, the next written at
/// `next` (a ring of at most [`MAX_VELOCITY_WINDOW`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct VelocityWindow {
    /// Per fix: (east, north) residual, m/s, and σ², (m/s)².
    res: [[f64; 3]; MAX_VELOCITY_WINDOW],
    len: usize,
    next: usize,
}

impl VelocityWindow {
    /// No residual yet (a shadow just restarted).
    pub(super) const EMPTY: Self = Self {
        res: [[0.0; 3]; MAX_VELOCITY_WINDOW],
        len: 0,
        next: 0,
    };

    /// Keep one fix's residual (GNSS − shadow, east and north, m/s) with the
    /// fix's 1σ `sigma` per axis, the last `m` of them.
    pub(super) fn push(&mut self, residual: [f64; 2], sigma: f64, m: usize) {
        let m = m.clamp(1, MAX_VELOCITY_WINDOW);
        self.res[self.next] = [residual[0], residual[1], sigma * sigma];
        self.next = (self.next + 1) % m;
        self.len = (self.len + 1).min(m);
    }

    /// The mean of the kept residuals (east, north) and the GNSS variance of
    /// that mean, Σσ²/n² (the receiver's noise is independent from fix to fix);
    /// None before the first.
    pub(super) fn mean(&self) -> Option<([f64; 2], f64)> {
        if self.len == 0 {
            return None;
        }
        let (mut e, mut n, mut s2) = (0.0, 0.0, 0.0);
        for r in &self.res[..self.len] {
            e += r[0];
            n += r[1];
            s2 += r[2];
        }
        let k = self.len as f64;
        Some(([e / k, n / k], s2 / (k * k)))
    }
}

impl InsCheck {
    /// The statistic for the fix at `p` (`velocity`: the fix's velocity is in
    /// the windows), or, without one, why not: the shadows old enough were
    /// starved by a lossy stream, or none is old enough yet.
    pub(super) fn compute_statistic(&mut self, p: &Vector3<f64>, velocity: bool) {
        self.statistic = self.residual(p, velocity).filter(|s| s.is_finite());
        if self.statistic.is_some() {
            return;
        }
        let starved = self.shadows[..self.n_shadows].iter().any(|s| {
            s.is_live() && s.age_us() >= self.cfg.min_age_us && !s.fed_at(self.cfg.min_rate_hz)
        });
        self.stream_usable &= !starved;
        self.status = InsStatus::Unavailable(if starved {
            "IMU too slow over the inertial shadows' life (a lossy stream)"
        } else {
            "not aligned (no inertial shadow yet)"
        });
    }

    /// s_t against the live shadows of age ≥ `min_age_us` (≥ `velocity_min_age_us`
    /// when the fix has a `velocity`; the oldest or the largest,
    /// [`super::InsConfig::compare`]), None without one.
    fn residual(&mut self, p: &Vector3<f64>, velocity: bool) -> Option<f64> {
        let min_rate = self.cfg.min_rate_hz;
        let (pos_age, vel_age) = (self.cfg.min_age_us, self.cfg.velocity_min_age_us);
        // A shadow takes part from the younger of its parts' ages (the velocity's
        // only with a velocity), each part from its own.
        let first_age = if velocity {
            pos_age.min(vel_age)
        } else {
            pos_age
        };
        let old_enough = self.shadows[..self.n_shadows]
            .iter()
            .zip(&self.velocity)
            .enumerate()
            .filter(|(_, (s, _))| s.is_live() && s.age_us() >= first_age && s.fed_at(min_rate));
        let parts = |sh: &Shadow, window: &VelocityWindow| {
            let age = sh.age_us();
            self.residual_parts(sh, window, p, age >= pos_age, velocity && age >= vel_age)
        };
        // (index, (s_t, the larger part)) of the compared shadow.
        let pick = match self.cfg.compare {
            ShadowCompare::Oldest => old_enough
                .min_by_key(|(_, (s, _))| s.start_us())
                .map(|(i, (sh, w))| (i, parts(sh, w))),
            ShadowCompare::Largest => {
                old_enough
                    .map(|(i, (sh, w))| (i, parts(sh, w)))
                    .reduce(|a, b| {
                        if b.1.0 > a.1.0 || a.1.0.is_nan() {
                            b
                        } else {
                            a
                        }
                    })
            }
        };
        self.compared = pick.map(|(i, _)| i);
        self.compared_part = pick.map_or(Part::Horizontal, |(_, (_, part))| part);
        pick.map(|(_, (s, _))| s)
    }

    /// s_t against one shadow, and which of its parts is the larger: its
    /// position parts with `positions`, its velocity part with `velocity` (each
    /// 0 otherwise: the shadow is younger than the part's age, or the fix has no
    /// velocity).
    fn residual_parts(
        &self,
        sh: &Shadow,
        window: &VelocityWindow,
        p: &Vector3<f64>,
        positions: bool,
        velocity: bool,
    ) -> (f64, Part) {
        let (horizontal, vertical) = if positions {
            self.position_parts(sh, p)
        } else {
            (0.0, 0.0)
        };
        // The velocity part: (w_e² + w_n²)/2, w_i² = (v_gnss,i − v_shadow,i)² /
        // (P_vv,i + attitude term + σ_vel²). A drag at v m/s puts v in it at
        // once, where the position part grows as v·t.
        // With M > 1 the residual is the mean of the last M fixes' (their GNSS
        // variance Σσ²/M²), the shadow's terms those of now: its error drifts
        // slowly over a window of 1–3 s.
        let velocity = match window.mean() {
            Some((r, s2)) if velocity => {
                let att = sh.attitude_velocity_var_m2_s2(&self.cfg.attitude_sigma());
                let pvv = sh.vel_var_m2_s2();
                let z2 = |i: usize| r[i] * r[i] / (pvv[i] + att[i] + s2);
                0.5 * (z2(0) + z2(1))
            }
            _ => 0.0,
        };
        let part = if vertical > horizontal.max(velocity) {
            Part::Vertical
        } else if velocity > horizontal {
            Part::Velocity
        } else {
            Part::Horizontal
        };
        (horizontal.max(velocity).max(vertical).sqrt(), part)
    }

    /// The horizontal part of s_t² against one shadow, and its vertical part
    /// (the GNSS height against the shadow's and, with baro samples this tick,
    /// against the baro height less the shadow's frozen baro bias).
    fn position_parts(&self, sh: &Shadow, p: &Vector3<f64>) -> (f64, f64) {
        let r = p - sh.pos_enu_m();
        let g = [
            self.cfg.gnss_sigma_h_m.powi(2),
            self.cfg.gnss_sigma_h_m.powi(2),
            self.cfg.gnss_sigma_v_m.powi(2),
        ];
        let att = sh.attitude_position_var_m2(&self.cfg.attitude_sigma());
        let ppp = sh.pos_var_m2();
        let norm = |i: usize| r[i] * r[i] / (ppp[i] + att[i] + g[i]);
        let horizontal = 0.5 * (norm(0) + norm(1));
        let mut sum = norm(2);
        let mut n = 1.0;
        if self.baro_n > 0 {
            let h = self.baro_sum_m / f64::from(self.baro_n);
            let rb = p.z - (h - sh.baro_bias_m());
            let sb = self.filter.config().baro_noise_m.powi(2) / f64::from(self.baro_n)
                + sh.baro_bias_var_m2()
                + g[2];
            sum += rb * rb / sb;
            n += 1.0;
        }
        (horizontal, sum / n)
    }

    /// When the drag that the last statistic shows began, µs: the onset of a
    /// hinge r(t) = a + v·(t − t0)⁺ fitted by least squares (over t0 at each
    /// stored fix time, a and v per axis in closed form) to the residuals of the
    /// shadow the statistic was taken against, each axis in units of its GNSS σ:
    /// the horizontal axes, or the vertical one when the statistic's vertical
    /// part was the larger (the altitude drift).
    /// A drag at constant velocity is a hinge exactly; BOCPD's run length dates
    /// instead the shift of the statistic, which grows gradually with the
    /// residual (7.8 s after the onset of 1–2 m/s drags, `docs/fallback.md`).
    /// None without a compared shadow or with fewer than 6 residuals, and None
    /// when the statistic's velocity part was the larger: a drag's Doppler steps
    /// at the onset, so the statistic steps too and BOCPD's run length dates it
    /// (the caller's default), where the position hinge, with no ramp yet at an
    /// alarm that comes at the onset, would fit noise. O(n²) in the shadow's residuals
    /// (≤ [`RESIDUAL_HISTORY`]): call it once, at the alarm.
    #[must_use]
    pub fn onset_estimate_us(&self) -> Option<u64> {
        if self.compared_part == Part::Velocity {
            return None;
        }
        let h = self.history.get(self.compared?)?;
        if h.len() < 6 {
            return None;
        }
        let secs = |t_us: u64| t_us as f64 * 1e-6;
        let mut best: Option<(f64, u64)> = None;
        let n = h.len() as f64;
        // Candidates leave at least 3 points on the ramp (v is then determined).
        for &(t0_us, _) in h.iter().take(h.len() - 3) {
            let t0 = secs(t0_us);
            let (mut sx, mut sxx) = (0.0, 0.0);
            for &(t_us, _) in h {
                let x = (secs(t_us) - t0).max(0.0);
                sx += x;
                sxx += x * x;
            }
            let var_x = sxx - sx * sx / n;
            if var_x <= 0.0 {
                continue;
            }
            let mut ss = 0.0;
            let axes = if self.compared_part == Part::Vertical {
                2..3
            } else {
                0..2
            };
            for axis in axes {
                let (mut sy, mut syy, mut sxy) = (0.0, 0.0, 0.0);
                for &(t_us, r) in h {
                    let x = (secs(t_us) - t0).max(0.0);
                    let y = r[axis];
                    sy += y;
                    syy += y * y;
                    sxy += x * y;
                }
                let cov_xy = sxy - sx * sy / n;
                // The residual sum of squares of the simple regression y ~ a + v x.
                ss += (syy - sy * sy / n) - cov_xy * cov_xy / var_x;
            }
            if best.is_none_or(|(b, _)| ss < b) {
                best = Some((ss, t0_us));
            }
        }
        best.map(|(_, t0)| t0)
    }
}
