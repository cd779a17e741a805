//! An unaided copy of the filter (a "shadow", the shadow-INS idea of Kujur et
//! al., NAVIGATION 2024, and Zhang et al., IEEE Sensors J. 2022): position and
//! velocity integrated from the IMU alone since its restart from the aided
//! filter, with the filter's accelerometer bias, baro bias and attitude-error
//! estimates frozen at the restart, and per ENU axis the 3×3 covariance of
//! (δp, δv, δb_a) grown by the filter's noise model.
//!
//! The mechanisation is the filter's (`strapdown.rs`: the same error terms
//! and the same exact integration, Groves §5.4). The covariance is the filter's
//! error model restricted to one axis's (δp, δv, δb_a) without the attitude
//! coupling (Groves §14.2.1 with J = 0): Φ = [[1, dt, −½dt²], [0, 1, −dt],
//! [0, 0, 1]], Q from the filter's densities. The published attitude's error is
//! instead a consider term added to the covariance when it is read
//! ([`Shadow::attitude_position_var_m2`]), so a shadow carries no 13×13 P.
//!
//! Invariants: a shadow integrates only samples after its last one and at most
//! [`super::NavConfig::max_imu_dt_s`] apart; the first longer interval ends its
//! life (it is no longer a reference: the aided filter coasts over such a gap).

use super::config::NavConfig;
use super::strapdown::{G_ENU_M_S2, NoiseDensities, force_less_errors, integrate};
use super::{G0_M_S2, ImuSample, NavFilter};
use nalgebra::{Matrix3, Vector3};

/// 1σ of the published attitude's constant error that a shadow's covariance
/// considers (0 = not considered).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSigma {
    /// σ of the roll and of the pitch error, rad.
    pub tilt_rad: f64,
    /// σ of the yaw error, rad.
    pub yaw_rad: f64,
}

/// One unaided copy of the filter (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shadow {
    /// Time of the restart, µs.
    start_us: u64,
    /// Time of the last sample integrated, µs.
    t_us: u64,
    /// p: position, ENU m.
    pos_enu_m: Vector3<f64>,
    /// v: velocity, ENU m/s.
    vel_enu_m_s: Vector3<f64>,
    /// b_a: the aided filter's level-frame accelerometer bias at the restart,
    /// frozen, m/s².
    bias_enu_m_s2: Vector3<f64>,
    /// ε: the aided filter's estimate of the published attitude's error at the
    /// restart, frozen like the bias (rad: roll, pitch, yaw).
    attitude_error_rad: Vector3<f64>,
    /// b_baro: the aided filter's baro bias at the restart, frozen, m.
    baro_bias_m: f64,
    /// var(b_baro), grown by the baro bias random walk, m².
    baro_bias_var_m2: f64,
    /// Per ENU axis: the 3×3 covariance of (δp, δv, δb_a).
    cov: [Matrix3<f64>; 3],
    /// V = ∫ (f − g_up) dt since the restart, ENU, m/s.
    manoeuvre_v_m_s: Vector3<f64>,
    /// G = ∬ (f − g_up) dt² since the restart, ENU, m: the lever of a
    /// constant attitude error on the shadow's position (δp = δθ × G).
    manoeuvre_p_m: Vector3<f64>,
    /// The heading (ENU, counter-clockwise from east) of the first sample
    /// since the restart: (cos, sin); None before it.
    heading0: Option<(f64, f64)>,
    /// ∫ (R(θ) − R(θ0)) dt, as (c, s) of the rotation-difference matrix
    /// [[c, −s], [s, c]], s.
    turn_v: (f64, f64),
    /// ∬ (R(θ) − R(θ0)) dt², likewise, s²: the lever of a body-level
    /// acceleration error e (the published roll/pitch error times g) on the
    /// shadow's horizontal position, δp_h = M e.
    turn_p: (f64, f64),
    /// IMU samples integrated since the restart (its rate over its life).
    samples: u32,
    /// False before the first restart and after a gap.
    live: bool,
}

impl Shadow {
    /// A shadow that is not running (before its first restart).
    pub const DEAD: Self = Self {
        start_us: 0,
        t_us: 0,
        pos_enu_m: Vector3::new(0.0, 0.0, 0.0),
        vel_enu_m_s: Vector3::new(0.0, 0.0, 0.0),
        bias_enu_m_s2: Vector3::new(0.0, 0.0, 0.0),
        attitude_error_rad: Vector3::new(0.0, 0.0, 0.0),
        baro_bias_m: 0.0,
        baro_bias_var_m2: 0.0,
        cov: [Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0); 3],
        manoeuvre_v_m_s: Vector3::new(0.0, 0.0, 0.0),
        manoeuvre_p_m: Vector3::new(0.0, 0.0, 0.0),
        heading0: None,
        turn_v: (0.0, 0.0),
        turn_p: (0.0, 0.0),
        samples: 0,
        live: false,
    };

    /// A shadow started from the filter's current state: its position,
    /// velocity, biases and attitude error, and its covariance blocks
    /// ([`super::NavState::axis_pvb_covs`], [`super::NavState::baro_bias_var_m2`]);
    /// [`Self::DEAD`] while the filter is not initialised.
    pub fn restart(filter: &NavFilter) -> Self {
        let Some(x) = filter.state() else {
            return Self::DEAD;
        };
        Self {
            start_us: x.t_us,
            t_us: x.t_us,
            pos_enu_m: x.pos_enu_m,
            vel_enu_m_s: x.vel_enu_m_s,
            bias_enu_m_s2: x.accel_bias_enu_m_s2,
            attitude_error_rad: x.attitude_error_rad,
            baro_bias_m: x.baro_bias_m,
            baro_bias_var_m2: x.baro_bias_var_m2(),
            cov: x.axis_pvb_covs(),
            manoeuvre_v_m_s: Vector3::zeros(),
            manoeuvre_p_m: Vector3::zeros(),
            heading0: None,
            turn_v: (0.0, 0.0),
            turn_p: (0.0, 0.0),
            samples: 0,
            live: true,
        }
    }

    /// Whether the shadow runs (restarted, and no gap since).
    #[must_use]
    pub fn is_live(&self) -> bool {
        self.live
    }

    /// Time of the restart, µs.
    #[must_use]
    pub fn start_us(&self) -> u64 {
        self.start_us
    }

    /// Time integrated since the restart, µs.
    #[must_use]
    pub fn age_us(&self) -> u64 {
        self.t_us.saturating_sub(self.start_us)
    }

    /// p, ENU m.
    #[must_use]
    pub fn pos_enu_m(&self) -> &Vector3<f64> {
        &self.pos_enu_m
    }

    /// v, ENU m/s.
    #[must_use]
    pub fn vel_enu_m_s(&self) -> &Vector3<f64> {
        &self.vel_enu_m_s
    }

    /// P_pp per ENU axis, m².
    #[must_use]
    pub fn pos_var_m2(&self) -> [f64; 3] {
        self.cov.map(|c| c[(0, 0)])
    }

    /// P_vv per ENU axis, (m/s)².
    #[must_use]
    pub fn vel_var_m2_s2(&self) -> [f64; 3] {
        self.cov.map(|c| c[(1, 1)])
    }

    /// The frozen baro bias, m.
    #[must_use]
    pub fn baro_bias_m(&self) -> f64 {
        self.baro_bias_m
    }

    /// var(b_baro), m².
    #[must_use]
    pub fn baro_bias_var_m2(&self) -> f64 {
        self.baro_bias_var_m2
    }

    /// Whether this copy integrated at least `min_rate_hz` over its whole life
    /// (a lossy stream's gaps hold one sample's force over several periods; a
    /// statistic calibrated on a lossless stream does not cover them, and a
    /// long-lived copy accumulates them).
    #[must_use]
    pub fn fed_at(&self, min_rate_hz: u32) -> bool {
        let age_s = self.age_us() as f64 * 1e-6;
        age_s > 0.0 && f64::from(self.samples) >= f64::from(min_rate_hz) * age_s
    }

    /// One IMU sample: the filter's mechanisation with the frozen bias and
    /// attitude error (`strapdown.rs`), the manoeuvre and turn integrals,
    /// and the per-axis covariance. `fj` = [`super::specific_force_and_jacobian`]
    /// of `s` (shared with the filter and the other shadows); `heading` =
    /// (cos θ, sin θ) of the sample's yaw in ENU. A sample not after the last one
    /// is ignored; an interval over `max_imu_dt_s` ends the shadow's life.
    pub fn predict(
        &mut self,
        s: &ImuSample,
        (f_enu, j): &(Vector3<f64>, Matrix3<f64>),
        heading: (f64, f64),
        cfg: &NavConfig,
    ) {
        if !self.live || s.t_us <= self.t_us {
            return;
        }
        let h0 = *self.heading0.get_or_insert(heading);
        let dt = (s.t_us - self.t_us) as f64 * 1e-6;
        if dt > cfg.max_imu_dt_s {
            // A gap the filter would coast over: this copy is no reference any more.
            self.live = false;
            return;
        }
        let m = f_enu + G_ENU_M_S2;
        let a = force_less_errors(&m, j, &self.attitude_error_rad, &self.bias_enu_m_s2);
        integrate(&mut self.pos_enu_m, &mut self.vel_enu_m_s, &a, dt);
        integrate(&mut self.manoeuvre_p_m, &mut self.manoeuvre_v_m_s, &m, dt);
        let d = (heading.0 - h0.0, heading.1 - h0.1);
        self.turn_p.0 += self.turn_v.0 * dt + d.0 * 0.5 * dt * dt;
        self.turn_p.1 += self.turn_v.1 * dt + d.1 * 0.5 * dt * dt;
        self.turn_v.0 += d.0 * dt;
        self.turn_v.1 += d.1 * dt;
        self.samples = self.samples.saturating_add(1);
        let q = NoiseDensities::of(cfg);
        let qa = axis_noise(q.qv, q.qb, dt);
        for c in &mut self.cov {
            *c = propagate_axis(c, dt, &qa);
        }
        self.baro_bias_var_m2 += q.qh * dt;
        self.t_us = s.t_us;
    }

    /// The per-axis diagonal of the position covariance a constant published
    /// attitude error adds, m². Two parts (Groves §14.2.4's δψ × f coupling):
    /// - the manoeuvre: Cov(δθ × G) = \[G\]× Σ_θ \[G\]×ᵀ, Σ_θ = diag(σ_tilt²,
    ///   σ_tilt², σ_yaw²), G = ∬ (f − g_up) dt²;
    /// - the turn: the roll/pitch error is fixed in the body's level axes, so
    ///   its g·δθ (which the aided filter's level-frame bias learnt at the
    ///   restart heading θ0) turns with the heading: δp_h = M e,
    ///   M = ∬ (R(θ) − R(θ0)) dt², e ~ N(0, (g σ_tilt)² I), Cov = (g σ_tilt)² M Mᵀ
    ///   with M Mᵀ = (c² + s²) I for M = [[c, −s], [s, c]]. A body-fixed
    ///   accelerometer bias acts the same way (the simulator's is level-fixed).
    #[must_use]
    pub fn attitude_position_var_m2(&self, sigma: &AttitudeSigma) -> [f64; 3] {
        attitude_var(&self.manoeuvre_p_m, self.turn_p, sigma)
    }

    /// The per-axis horizontal diagonal of the velocity covariance the same
    /// constant attitude error adds, (m/s)²: [`Self::attitude_position_var_m2`]
    /// with the single integrals V = ∫ (f − g_up) dt and ∫ (R(θ) − R(θ0)) dt.
    #[must_use]
    pub fn attitude_velocity_var_m2_s2(&self, sigma: &AttitudeSigma) -> [f64; 2] {
        let [e, n, _] = attitude_var(&self.manoeuvre_v_m_s, self.turn_v, sigma);
        [e, n]
    }
}

/// The per-axis diagonal a constant published attitude error adds through a
/// shadow's lever `g` (∬ or ∫ of f − g_up) and its turn integral `(c, s)`
/// ([`Shadow::attitude_position_var_m2`] gives the model).
fn attitude_var(g: &Vector3<f64>, (c, s): (f64, f64), sigma: &AttitudeSigma) -> [f64; 3] {
    let (t2, y2) = (sigma.tilt_rad.powi(2), sigma.yaw_rad.powi(2));
    let turn = (c * c + s * s) * t2 * G0_M_S2 * G0_M_S2;
    [
        g.y * g.y * y2 + g.z * g.z * t2 + turn,
        g.x * g.x * y2 + g.z * g.z * t2 + turn,
        (g.x * g.x + g.y * g.y) * t2,
    ]
}

// The per-axis Φ and Q below are the filter's error model for one axis's
// (δp, δv, δb_a) with J = 0, but not its code: the filter's propagation acts on
// the 13-state P in place with the attitude coupling and sums
// p + (dt·v − ½dt²·b) where these sum (p + dt·v) − ½dt²·b, and its Q_pv is
// q_v·(½dt²) where this one is ((q_v·½)·dt)·dt. Floating-point arithmetic does
// not associate, so sharing the code would change the shadows' bits and with
// them the `ins` statistic its detector was calibrated on.

/// Q for one axis's (δp, δv, δb) over `dt`: the exact discretisation of white
/// velocity noise of density `qv` (Q_pp = qv dt³/3, Q_pv = qv dt²/2, Q_vv = qv dt)
/// and a bias random walk of density `qb` (Q_bb = qb dt), as the filter's.
fn axis_noise(qv: f64, qb: f64, dt: f64) -> Matrix3<f64> {
    Matrix3::new(
        qv * dt * dt * dt / 3.0,
        qv * 0.5 * dt * dt,
        0.0,
        qv * 0.5 * dt * dt,
        qv * dt,
        0.0,
        0.0,
        0.0,
        qb * dt,
    )
}

/// Φ C Φᵀ + Q for one axis's (δp, δv, δb) covariance, Φ = [[1, dt, −½dt²],
/// [0, 1, −dt], [0, 0, 1]]: the dense product's sums with the zero and unit terms
/// of Φ left out, in the same order, hence the same bits as `phi * c *
/// phi.transpose() + q` (tested) at a third of its multiplications.
fn propagate_axis(c: &Matrix3<f64>, dt: f64, q: &Matrix3<f64>) -> Matrix3<f64> {
    let (p01, p02, p12) = (dt, -0.5 * dt * dt, -dt);
    let mut a = Matrix3::zeros();
    for j in 0..3 {
        a[(0, j)] = (c[(0, j)] + p01 * c[(1, j)]) + p02 * c[(2, j)];
        a[(1, j)] = c[(1, j)] + p12 * c[(2, j)];
        a[(2, j)] = c[(2, j)];
    }
    let mut b = *q;
    for i in 0..3 {
        b[(i, 0)] += (a[(i, 0)] + a[(i, 1)] * p01) + a[(i, 2)] * p02;
        b[(i, 1)] += a[(i, 1)] + a[(i, 2)] * p12;
        b[(i, 2)] += a[(i, 2)];
    }
    b
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;

    /// A level, hovering IMU sample (specific force −g along body z) at `t_us`
    /// with heading `yaw_rad`.
    fn hover_sample(t_us: u64, yaw_rad: f64) -> ImuSample {
        ImuSample {
            t_us,
            specific_force_frd_m_s2: Vector3::new(0.0, 0.0, -G0_M_S2),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad,
        }
    }

    /// The published attitude's grade the `ins` check's default design
    /// considers: 0.1° roll/pitch, 1° yaw (`docs/sensors.md`).
    const SIGMA: AttitudeSigma = AttitudeSigma {
        tilt_rad: 0.1f64.to_radians(),
        yaw_rad: 1f64.to_radians(),
    };

    /// A live shadow at rest, and hovering samples (f = −g along body z) at 50 Hz
    /// whose yaw follows `yaw(k)`.
    fn turn_var(yaw: impl Fn(u64) -> f64, sigma: &AttitudeSigma) -> [f64; 3] {
        let mut sh = Shadow {
            live: true,
            ..Shadow::DEAD
        };
        let nav = NavConfig::default();
        for k in 1..=1_000u64 {
            let y = yaw(k);
            let s = hover_sample(k * 20_000, y);
            let (sy, cy) = y.sin_cos();
            sh.predict(
                &s,
                &super::super::specific_force_and_jacobian(&s),
                (sy, cy),
                &nav,
            );
        }
        sh.attitude_position_var_m2(sigma)
    }

    #[test]
    fn the_structured_propagation_is_the_dense_product_bit_for_bit() {
        // xorshift64: deterministic, and enough for a spread of magnitudes.
        let mut x: u64 = 0x1234_5678_9abc_def1;
        let mut r = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for _ in 0..20_000 {
            let dt = 0.02 * (1.0 + 0.5 * r());
            let mut c = Matrix3::zeros();
            for i in 0..3 {
                for j in i..3 {
                    let v = r() * 10f64.powi((r() * 6.0) as i32);
                    c[(i, j)] = v;
                    c[(j, i)] = v;
                }
            }
            let q = axis_noise(r().abs() * 1e-3, r().abs() * 1e-6, dt);
            let phi = Matrix3::new(1.0, dt, -0.5 * dt * dt, 0.0, 1.0, -dt, 0.0, 0.0, 1.0);
            assert_eq!(propagate_axis(&c, dt, &q), phi * c * phi.transpose() + q);
        }
    }

    #[test]
    fn the_attitude_term_grows_in_a_turn_and_not_on_a_straight_line() {
        // 20 s straight and level: no manoeuvre, no turn, nothing added.
        let straight = turn_var(|_| 0.7, &SIGMA);
        assert!(straight.iter().all(|v| v.abs() < 1e-9), "{straight:?}");
        // The same 20 s turning at 9°/s (half a turn): the body-fixed roll/pitch
        // error turns with the heading. M = ∬ (R(θ) − R(θ0)) dt² is of the order of
        // t² = 400 s², so its 1σ is ≈ g·0.1°·|M| — metres, not millimetres.
        let turning = turn_var(|k| 0.7 + (k as f64 * 0.02) * 9f64.to_radians(), &SIGMA);
        assert!(turning[0] > 1.0 && turning[1] > 1.0, "{turning:?}");
        assert_eq!(turning[2], 0.0, "level hover: no vertical part");
        // Without the considered σ's the term is off.
        let off = AttitudeSigma {
            tilt_rad: 0.0,
            yaw_rad: 0.0,
        };
        assert_eq!(turn_var(|k| k as f64 * 0.003, &off), [0.0; 3]);
    }
}
