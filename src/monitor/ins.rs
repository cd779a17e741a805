//! The inertial side of the tick (issue 13): the IMU and baro samples that arrived
//! since the last fix, and whether the `ins` consistency check can run.
//!
//! This file is the interface the daemon and the evaluation push samples through
//! ([`crate::monitor::Monitor::push_imu`], [`crate::monitor::Monitor::push_baro`]) and
//! read the check's availability from ([`crate::monitor::Monitor::ins_status`]). The
//! buffer is bounded: at most [`MAX_SAMPLES_PER_TICK`] of each kind are kept between
//! two ticks (the oldest dropped and counted), so a flood cannot grow memory.

use std::collections::VecDeque;

use crate::nav::{BaroSample, ImuSample};

/// Samples of one kind kept between two ticks: 4 s of a 50 Hz IMU at a 5 Hz fix
/// rate is 200; a gap longer than that makes `ins` unavailable anyway.
pub const MAX_SAMPLES_PER_TICK: usize = 256;

/// Whether the `ins` check runs, and if not why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InsStatus {
    /// The filter is aligned and fed: the `ins` statistic is computed each tick.
    Available,
    /// Not running; the reason in words (no IMU, stale IMU, IMU too slow, no attitude,
    /// not aligned yet, …). The q-based detectors keep running.
    Unavailable(&'static str),
}

impl InsStatus {
    /// True when available.
    #[must_use]
    pub fn is_available(self) -> bool {
        matches!(self, Self::Available)
    }
}

/// The samples that arrived since the last tick (bounded, oldest dropped).
#[derive(Debug, Clone, Default)]
pub struct SampleBuffer {
    imu: VecDeque<ImuSample>,
    baro: VecDeque<BaroSample>,
    dropped: u64,
}

impl SampleBuffer {
    /// Queue an IMU sample; the oldest goes when full.
    pub fn push_imu(&mut self, s: ImuSample) {
        if self.imu.len() >= MAX_SAMPLES_PER_TICK {
            self.imu.pop_front();
            self.dropped += 1;
        }
        self.imu.push_back(s);
    }

    /// Queue a baro sample; the oldest goes when full.
    pub fn push_baro(&mut self, s: BaroSample) {
        if self.baro.len() >= MAX_SAMPLES_PER_TICK {
            self.baro.pop_front();
            self.dropped += 1;
        }
        self.baro.push_back(s);
    }

    /// Take the IMU samples queued so far, in arrival order.
    pub fn drain_imu(&mut self) -> std::collections::vec_deque::Drain<'_, ImuSample> {
        self.imu.drain(..)
    }

    /// Take the baro samples queued so far, in arrival order.
    pub fn drain_baro(&mut self) -> std::collections::vec_deque::Drain<'_, BaroSample> {
        self.baro.drain(..)
    }

    /// Samples dropped because the buffer was full.
    #[must_use]
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Forget everything queued.
    pub fn clear(&mut self) {
        self.imu.clear();
        self.baro.clear();
    }
}

// ---------------------------------------------------------------------------
// The check itself.
// ---------------------------------------------------------------------------

use nalgebra::{Matrix3, Vector3};

use super::inputs::GroundVelocity;
use crate::nav::{G0_M_S2, GnssFix, NavConfig, NavFilter, specific_force_and_jacobian};

/// Settings of the `ins` check. Defaults are the documented ones (`docs/nav.md`,
/// "The `ins` check").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InsConfig {
    /// W: a shadow's lifetime, µs. Each of the [`InsConfig::shadow_count`] shadows
    /// restarts from the aided filter every W, staggered by W/N, so at any time
    /// one of them started at least W·(N−1)/N before and still holds the evidence
    /// of an onset after it (a restart hands the shadow the aided filter's state,
    /// which has absorbed a drag into its velocity). Default 32 s
    /// ([`InsShadowDesign::DEFAULT`], chosen on calibration seeds:
    /// `docs/measurements.md`, "Longer-lived shadows"; the former 12 s is
    /// [`InsShadowDesign::LEGACY`]).
    pub window_us: u64,
    /// N: the number of staggered shadows (1..=[`MAX_SHADOWS`]). Default 4.
    pub shadow_count: usize,
    /// A shadow's position parts are compared only from this age on, µs
    /// (younger ones carry too little inertial evidence). Default 6 s (its
    /// velocity part from [`Self::velocity_min_age_us`], 1 s: with a GNSS
    /// velocity the statistic is available from `align_us` + 1 s = 7 s, without
    /// from `align_us` + 6 s = 12 s).
    pub min_age_us: u64,
    /// Which of the shadows at least `min_age_us` old the statistic is taken
    /// against. Default [`ShadowCompare::Largest`].
    pub compare: ShadowCompare,
    /// IMU older than this at a tick makes the check unavailable, µs. Default 0.5 s.
    pub stale_us: u64,
    /// Fewer IMU samples than this in the last second makes it unavailable. Default 10.
    pub min_rate_hz: u32,
    /// Aided flight before the first shadow starts, µs (velocity and bias
    /// converge). Default 6 s: the statistic is available from 12 s.
    pub align_us: u64,
    /// 1σ of the GNSS horizontal error assumed in the normalisation, m. Default 1.0.
    pub gnss_sigma_h_m: f64,
    /// 1σ of the GNSS vertical error assumed, m. Default 2.0.
    pub gnss_sigma_v_m: f64,
    /// 1σ the aided filter gives each fix (horizontal), m. Default 3.0: looser
    /// than the noise, so that a slow drag is absorbed slowly into the reference
    /// the shadows restart from (its velocity bandwidth falls with R).
    pub aiding_sigma_h_m: f64,
    /// 1σ the aided filter gives each fix (vertical), m. Default 4.0.
    pub aiding_sigma_v_m: f64,
    /// 1σ of the published roll and pitch error the shadows' covariance
    /// considers, rad (0 = not considered). A constant attitude error δθ
    /// turns the specific force into an acceleration error δθ × f; the level
    /// part (δθ × g) is learnt by the aided filter's bias before a restart, so
    /// the shadow's position error is δθ × G with G = ∬ (f − g_up) dt², the
    /// manoeuvre's double-integrated specific force since the restart
    /// (Groves, *Principles of GNSS, Inertial, and Multisensor Integrated
    /// Navigation Systems*, 2nd ed., §14.2.4, the attitude-error coupling of
    /// the navigation-frame error equations; held here as a consider state).
    pub attitude_tilt_sigma_rad: f64,
    /// 1σ of the published yaw error considered likewise, rad (0 = not
    /// considered): the heading error turns a horizontal manoeuvre's f_h into
    /// an error |f_h|·δψ across it.
    pub attitude_yaw_sigma_rad: f64,
    /// Whether the fix's horizontal velocity, when it has one, aids the filter
    /// and enters the statistic (its own part, see [`InsCheck`]). From
    /// [`InsShadowDesign::gnss_velocity`]; default true.
    pub gnss_velocity: bool,
    /// 1σ of the GNSS horizontal velocity assumed, per axis, m/s: the floor of
    /// the fix's `vel_acc`, and its value when the fix sends none. Default 0.1.
    pub gnss_sigma_vel_m_s: f64,
    /// M, the fixes whose velocity residuals are averaged in the velocity part
    /// (1..=[`MAX_VELOCITY_WINDOW`]). From [`InsShadowDesign::velocity_window`].
    pub velocity_window: usize,
    /// The age from which a shadow's velocity part is compared, µs (its
    /// position parts from `min_age_us`). From
    /// [`InsShadowDesign::velocity_min_age_s`] (None: `min_age_us`).
    pub velocity_min_age_us: u64,
}

impl Default for InsConfig {
    /// The documented defaults with [`InsShadowDesign::DEFAULT`].
    fn default() -> Self {
        Self {
            window_us: 0,
            shadow_count: 0,
            min_age_us: 0,
            compare: ShadowCompare::Largest,
            stale_us: 500_000,
            min_rate_hz: 10,
            align_us: 6_000_000,
            gnss_sigma_h_m: 1.0,
            gnss_sigma_v_m: 2.0,
            aiding_sigma_h_m: 1.0,
            aiding_sigma_v_m: 4.0,
            attitude_tilt_sigma_rad: 0.0,
            attitude_yaw_sigma_rad: 0.0,
            gnss_velocity: false,
            gnss_sigma_vel_m_s: 0.1,
            velocity_window: 1,
            velocity_min_age_us: 0,
        }
        .with_shadows(&InsShadowDesign::DEFAULT)
    }
}

impl InsConfig {
    /// These settings with the shadows of `d`.
    #[must_use]
    pub fn with_shadows(self, d: &InsShadowDesign) -> Self {
        let us = |s: f64| (s * 1e6).round().max(0.0) as u64;
        Self {
            window_us: us(d.window_s),
            shadow_count: d.count,
            min_age_us: us(d.min_age_s),
            compare: d.compare,
            attitude_tilt_sigma_rad: d.attitude_tilt_sigma_deg.to_radians(),
            attitude_yaw_sigma_rad: d.attitude_yaw_sigma_deg.to_radians(),
            gnss_velocity: d.gnss_velocity,
            velocity_window: d.velocity_window as usize,
            velocity_min_age_us: us(d.velocity_min_age_s.unwrap_or(d.min_age_s)),
            ..self
        }
    }
}

pub use crate::agent::model::{InsShadowDesign, ShadowCompare};

/// The most shadows [`InsConfig::shadow_count`] may ask for (a fixed array: no
/// allocation on the tick).
pub const MAX_SHADOWS: usize = 8;

/// The most fixes [`InsConfig::velocity_window`] may average (a fixed array
/// per shadow).
pub const MAX_VELOCITY_WINDOW: usize = 16;

/// The per-axis diagonal a constant published attitude error adds through a
/// shadow's lever `g` (∬ or ∫ of f − g_up) and its turn integral `(c, s)`
/// ([`Shadow::attitude_position_var_m2`] gives the model).
fn attitude_var(g: &Vector3<f64>, (c, s): (f64, f64), cfg: &InsConfig) -> [f64; 3] {
    let (t2, y2) = (
        cfg.attitude_tilt_sigma_rad.powi(2),
        cfg.attitude_yaw_sigma_rad.powi(2),
    );
    let turn = (c * c + s * s) * t2 * G0_M_S2 * G0_M_S2;
    [
        g.y * g.y * y2 + g.z * g.z * t2 + turn,
        g.x * g.x * y2 + g.z * g.z * t2 + turn,
        (g.x * g.x + g.y * g.y) * t2,
    ]
}

/// One unaided copy: position and velocity integrated from the IMU alone since its
/// restart, with the aided filter's bias and baro bias frozen at the restart and a
/// per-axis covariance of (δp, δv, δb) grown by the same error model as the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Shadow {
    start_us: u64,
    t_us: u64,
    pos_enu_m: Vector3<f64>,
    vel_enu_m_s: Vector3<f64>,
    bias_enu_m_s2: Vector3<f64>,
    /// The aided filter's estimate of the published attitude's error at the
    /// restart, frozen like the bias (rad: roll, pitch, yaw).
    attitude_error_rad: Vector3<f64>,
    baro_bias_m: f64,
    baro_bias_var_m2: f64,
    /// Per ENU axis: the 3×3 covariance of (δp, δv, δb).
    cov: [Matrix3<f64>; 3],
    /// ∫ (f − g_up) dt since the restart, ENU, m/s.
    manoeuvre_v_m_s: Vector3<f64>,
    /// G = ∬ (f − g_up) dt² since the restart, ENU, m: the lever of a
    /// constant attitude error on the shadow's position (δp = δθ × G).
    manoeuvre_p_m: Vector3<f64>,
    /// The heading (ENU, counter-clockwise from east) of the first sample
    /// since the restart: (cos, sin); None before it.
    heading0: Option<(f64, f64)>,
    /// ∫ (R(θ) − R(θ0)) dt and ∬ (R(θ) − R(θ0)) dt², each as (c, s) of the
    /// rotation-difference matrix [[c, −s], [s, c]]: the lever of a
    /// body-level acceleration error e (the published roll/pitch error times g)
    /// on the shadow's horizontal position, δp_h = M e.
    turn_v: (f64, f64),
    turn_p: (f64, f64),
    /// IMU samples integrated since the restart (its rate over its life).
    samples: u32,
    /// The last fixes' horizontal velocity residuals (GNSS − shadow, m/s) and
    /// their GNSS variances: `vel_len` of them, the next written at `vel_next`
    /// (the ring of `InsCheck::recent_us`).
    vel_res: [[f64; 3]; MAX_VELOCITY_WINDOW],
    vel_len: usize,
    vel_next: usize,
    live: bool,
}

impl Shadow {
    const DEAD: Self = Self {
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
        vel_res: [[0.0; 3]; MAX_VELOCITY_WINDOW],
        vel_len: 0,
        vel_next: 0,
        live: false,
    };

    fn restart(filter: &NavFilter) -> Self {
        let Some(x) = filter.state() else {
            return Self::DEAD;
        };
        let mut cov = [Matrix3::zeros(); 3];
        for (i, c) in cov.iter_mut().enumerate() {
            for (r, rr) in [i, 3 + i, 6 + i].into_iter().enumerate() {
                for (k, cc) in [i, 3 + i, 6 + i].into_iter().enumerate() {
                    c[(r, k)] = x.cov[(rr, cc)];
                }
            }
        }
        Self {
            start_us: x.t_us,
            t_us: x.t_us,
            pos_enu_m: x.pos_enu_m,
            vel_enu_m_s: x.vel_enu_m_s,
            bias_enu_m_s2: x.accel_bias_enu_m_s2,
            attitude_error_rad: x.attitude_error_rad,
            baro_bias_m: x.baro_bias_m,
            baro_bias_var_m2: x.cov[(9, 9)],
            cov,
            manoeuvre_v_m_s: Vector3::zeros(),
            manoeuvre_p_m: Vector3::zeros(),
            heading0: None,
            turn_v: (0.0, 0.0),
            turn_p: (0.0, 0.0),
            samples: 0,
            vel_res: [[0.0; 3]; MAX_VELOCITY_WINDOW],
            vel_len: 0,
            vel_next: 0,
            live: true,
        }
    }

    /// Keep this fix's horizontal velocity residual against the copy (GNSS `v`
    /// with 1σ `sigma` per axis), the last `m` of them.
    fn push_velocity_residual(&mut self, v: [f64; 2], sigma: f64, m: usize) {
        let m = m.clamp(1, MAX_VELOCITY_WINDOW);
        let r = [
            v[0] - self.vel_enu_m_s[0],
            v[1] - self.vel_enu_m_s[1],
            sigma * sigma,
        ];
        self.vel_res[self.vel_next] = r;
        self.vel_next = (self.vel_next + 1) % m;
        self.vel_len = (self.vel_len + 1).min(m);
    }

    /// The mean of the kept velocity residuals (east, north) and the GNSS
    /// variance of that mean, Σσ²/n² (the receiver's noise is independent from
    /// fix to fix); None before the first.
    fn velocity_residual_mean(&self) -> Option<([f64; 2], f64)> {
        if self.vel_len == 0 {
            return None;
        }
        let (mut e, mut n, mut s2) = (0.0, 0.0, 0.0);
        for r in &self.vel_res[..self.vel_len] {
            e += r[0];
            n += r[1];
            s2 += r[2];
        }
        let k = self.vel_len as f64;
        Some(([e / k, n / k], s2 / (k * k)))
    }

    /// Whether this copy integrated at least `min_rate_hz` over its whole life
    /// (a lossy stream's gaps hold one sample's force over several periods; the
    /// calibration never saw them, and a 32 s copy accumulates them).
    fn fed_at(&self, min_rate_hz: u32) -> bool {
        let age_s = self.t_us.saturating_sub(self.start_us) as f64 * 1e-6;
        age_s > 0.0 && f64::from(self.samples) >= f64::from(min_rate_hz) * age_s
    }

    /// The filter's mechanisation with the frozen bias and attitude error
    /// (Groves §5.4, flat frame). `heading` = (cos θ, sin θ) of the sample's yaw
    /// in ENU. `fj` = [`specific_force_and_jacobian`] of `s`.
    fn predict(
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
            // A gap the filter would coast over: this copy is no longer a reference.
            self.live = false;
            return;
        }
        let m = f_enu + Vector3::new(0.0, 0.0, -G0_M_S2);
        let a = m - j * self.attitude_error_rad - self.bias_enu_m_s2;
        self.pos_enu_m += self.vel_enu_m_s * dt + a * (0.5 * dt * dt);
        self.vel_enu_m_s += a * dt;
        self.manoeuvre_p_m += self.manoeuvre_v_m_s * dt + m * (0.5 * dt * dt);
        self.manoeuvre_v_m_s += m * dt;
        let d = (heading.0 - h0.0, heading.1 - h0.1);
        self.turn_p.0 += self.turn_v.0 * dt + d.0 * 0.5 * dt * dt;
        self.turn_p.1 += self.turn_v.1 * dt + d.1 * 0.5 * dt * dt;
        self.turn_v.0 += d.0 * dt;
        self.turn_v.1 += d.1 * dt;
        self.samples = self.samples.saturating_add(1);
        let qv = cfg.velocity_random_walk_m_s_sqrt_s.powi(2);
        let qb = cfg.accel_bias_random_walk_m_s2_sqrt_s.powi(2);
        let q = axis_noise(qv, qb, dt);
        for c in &mut self.cov {
            *c = propagate_axis(c, dt, &q);
        }
        self.baro_bias_var_m2 += cfg.baro_bias_random_walk_m_sqrt_s.powi(2) * dt;
        self.t_us = s.t_us;
    }

    /// The per-axis diagonal of the position covariance a constant published
    /// attitude error adds, m². Two parts (Groves §14.2.4's δψ × f coupling):
    /// - the manoeuvre: Cov(δθ × G) = [G]× Σ_θ [G]×ᵀ, Σ_θ = diag(σ_tilt²,
    ///   σ_tilt², σ_yaw²), G = ∬ (f − g_up) dt²;
    /// - the turn: the roll/pitch error is fixed in the body's level axes, so
    ///   its g·δθ (which the aided filter's level-frame bias learnt at the
    ///   restart heading θ0) turns with the heading: δp_h = M e,
    ///   M = ∬ (R(θ) − R(θ0)) dt², e ~ N(0, (g σ_tilt)² I), Cov = (g σ_tilt)² M Mᵀ
    ///   with M Mᵀ = (c² + s²) I for M = [[c, −s], [s, c]]. A body-fixed
    ///   accelerometer bias acts the same way (the simulator's is level-fixed).
    fn attitude_position_var_m2(&self, cfg: &InsConfig) -> [f64; 3] {
        attitude_var(&self.manoeuvre_p_m, self.turn_p, cfg)
    }

    /// The per-axis horizontal diagonal of the velocity covariance the same
    /// constant attitude error adds, (m/s)²: [`Self::attitude_position_var_m2`]
    /// with the single integrals V = ∫ (f − g_up) dt and ∫ (R(θ) − R(θ0)) dt.
    fn attitude_velocity_var_m2_s2(&self, cfg: &InsConfig) -> [f64; 2] {
        let [e, n, _] = attitude_var(&self.manoeuvre_v_m_s, self.turn_v, cfg);
        [e, n]
    }
}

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

/// The `ins` consistency check (issue 13, beyond the paper): an aided
/// [`NavFilter`] and N staggered unaided shadows restarted from it (the shadow-INS idea of
/// Kujur et al., NAVIGATION 2024; Zhang et al., IEEE Sensors J. 2022).
///
/// Each tick, before the fix is applied, the statistic is the RMS normalised
/// residual of the fix against a shadow, plus the baro height, taken against the
/// oldest (or the largest over the) live shadows at least [`InsConfig::min_age_us`]
/// old ([`InsConfig::compare`]):
///
/// s_t = √max( (z_e² + z_n²)/2, (z_u² + z_b²)/2 ),  z_i² = r_i²/(P_pp,i + σ_g,i²),
/// z_b² = r_b²/S_b, r = p_gnss − p_shadow, r_b = p_gnss,up − (h_baro − b_baro),
///
/// with P_pp the shadow's grown position variance and
/// S_b = σ_baro²/n + var(b_baro) + σ_g,v². Nominal s_t ≈ 1; a drag of v m/s adds v·age to r. The fix is applied
/// to the aided filter only while GNSS is trusted (until the monitor latched).
///
/// The rollback (issue 14, [`InsCheck::roll_back`]): the filter's accelerometer
/// bias is frozen (a consider state, [`NavFilter::set_accel_bias_frozen`]), it
/// returns to its buffered state at the change point, drops every GNSS update
/// after it and re-propagates the buffered IMU and baro; from then on GNSS is
/// excluded: no later fix is applied whatever `trusted` says, with no timeout and
/// no covariance inflation, until [`InsCheck::resume_gnss`].
#[derive(Debug, Clone)]
pub struct InsCheck {
    cfg: InsConfig,
    filter: NavFilter,
    shadows: [Shadow; MAX_SHADOWS],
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
    /// Which of that statistic's parts was the larger.
    compared_part: Part,
}

/// Which part of the statistic was the larger ([`InsCheck`]'s s_t).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Part {
    /// The horizontal position residual.
    Horizontal,
    /// The horizontal velocity residual (GNSS velocity against the shadow's).
    Velocity,
    /// The GNSS height against the shadow and the baro.
    Vertical,
}

/// Residuals kept per shadow: 51 s at 10 Hz, 102 s at 5 Hz (a shadow lives W).
pub const RESIDUAL_HISTORY: usize = 512;

impl InsCheck {
    /// A check with these settings.
    ///
    /// # Errors
    /// [`crate::nav::NavError::InvalidConfig`] for an invalid navigation config.
    pub fn new(cfg: InsConfig, nav: NavConfig) -> Result<Self, crate::nav::NavError> {
        Ok(Self {
            cfg,
            filter: NavFilter::new(nav)?,
            shadows: [Shadow::DEAD; MAX_SHADOWS],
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
    /// alarm that comes at the onset, would fit noise (it dated the default
    /// rehearsal's drift 5.4 s early). O(n²) in the shadow's residuals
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

    /// Roll the filter back to its state at or before `t_us` (issue 14): freeze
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
        Some((x.cov[(0, 0)] + x.cov[(1, 1)]).sqrt())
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
        let nav = *self.filter.config();
        let n_shadows = self.cfg.shadow_count.clamp(1, MAX_SHADOWS);
        for s in samples.imu.drain(..) {
            let fresh = self.last_imu_us.is_none_or(|t| s.t_us > t);
            if !fresh {
                self.errors += 1;
                continue;
            }
            self.note_imu(s.t_us);
            if self.filter.state().is_some() {
                let fj = specific_force_and_jacobian(&s);
                match self.filter.predict_imu_enu(&s, &fj) {
                    Err(_) => {
                        self.errors += 1;
                        continue;
                    }
                    // The aided filter coasted over a gap at constant velocity,
                    // so its velocity and bias are no reference until GNSS has
                    // aided it for `align_us` again: the check re-aligns (the
                    // shadows, dead from the gap on, restart only then). Without
                    // it a shadow restarted at once copied the coasted velocity,
                    // and its velocity part, compared from 1 s, alarmed after a
                    // 5 s link cut (`tests/link_quality.rs`).
                    Ok(crate::nav::ImuStep::Gap { .. }) => {
                        self.aided_since_us = Some(s.t_us);
                    }
                    Ok(_) => {}
                }
                // The heading in ENU (θ = π/2 − ψ): cos θ = sin ψ, sin θ = cos ψ.
                let (sy, cy) = s.yaw_rad.sin_cos();
                for sh in &mut self.shadows[..n_shadows] {
                    sh.predict(&s, &fj, (sy, cy), &nav);
                }
            }
        }
        for b in samples.baro.drain(..) {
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
            // Initialise on the first fix that comes with a live IMU.
            if self.last_imu_us.is_some() {
                let baro = self.pending_baro.take();
                if self.filter.initialise(&fix, baro.as_ref()).is_err() {
                    self.errors += 1;
                } else {
                    self.aided_since_us = Some(now_us);
                }
            }
            self.status = self.availability(now_us);
            return None;
        }
        // The fix's velocity, with its σ floored (None when not used or not finite).
        let vel = fix_vel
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
            });
        if let Some((v, sigma)) = vel {
            let m = self.cfg.velocity_window;
            for sh in self.shadows[..n_shadows].iter_mut().filter(|s| s.live) {
                sh.push_velocity_residual(v, sigma, m);
            }
        }
        if self.status.is_available() {
            self.statistic = self.residual(p, vel.is_some()).filter(|s| s.is_finite());
            if self.statistic.is_none() {
                let n = self.cfg.shadow_count.clamp(1, MAX_SHADOWS);
                let starved = self.shadows[..n].iter().any(|s| {
                    s.live
                        && s.t_us.saturating_sub(s.start_us) >= self.cfg.min_age_us
                        && !s.fed_at(self.cfg.min_rate_hz)
                });
                self.stream_usable &= !starved;
                self.status = InsStatus::Unavailable(if starved {
                    "IMU too slow over the inertial shadows' life (a lossy stream)"
                } else {
                    "not aligned (no inertial shadow yet)"
                });
            }
        }
        // Every live shadow's residual against this fix, for the onset estimate.
        let sig = [
            self.cfg.gnss_sigma_h_m,
            self.cfg.gnss_sigma_h_m,
            self.cfg.gnss_sigma_v_m,
        ];
        for (sh, h) in self.shadows[..n_shadows].iter().zip(&mut self.history) {
            if sh.live {
                if h.len() >= RESIDUAL_HISTORY {
                    h.pop_front();
                }
                let r = p - sh.pos_enu_m;
                h.push_back((now_us, [r.x / sig[0], r.y / sig[1], r.z / sig[2]]));
            }
        }
        // The shadows restart from the aided state before this fix is applied
        // (their reference is then the inertial prediction, never this fix).
        let w = self.cfg.window_us;
        let stagger = w / n_shadows as u64;
        let t_f = self.filter.state().map_or(now_us, |x| x.t_us);
        let aided_for = self.aided_since_us.map_or(0, |a| t_f.saturating_sub(a));
        for (i, sh) in self.shadows[..n_shadows].iter_mut().enumerate() {
            let due = !sh.live || t_f.saturating_sub(sh.start_us) >= w;
            // No shadow starts before the aided filter is aligned (its bias and
            // velocity converged), and shadow i a stagger W/N after shadow i − 1.
            let start_ok = aided_for >= self.cfg.align_us + i as u64 * stagger;
            if due && start_ok {
                *sh = Shadow::restart(&self.filter);

                self.history[i].clear();
            }
        }
        self.filter.set_gnss_trusted(trusted && !self.gnss_excluded);
        if let Some((v, sigma)) = vel
            && self.filter.update_gnss_velocity_h(v, sigma).is_err()
        {
            self.errors += 1;
        }
        match self.filter.update_gnss(&fix) {
            Ok(r) if r.applied => self.gnss_applied += 1,
            Ok(_) => {}
            Err(_) => self.errors += 1,
        }
        self.statistic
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

    /// s_t against the live shadows of age ≥ `min_age_us` (≥ `velocity_min_age_us`
    /// when the fix has a `velocity`; the oldest or the largest,
    /// [`InsConfig::compare`]), None without one.
    fn residual(&mut self, p: &Vector3<f64>, velocity: bool) -> Option<f64> {
        let n = self.cfg.shadow_count.clamp(1, MAX_SHADOWS);
        let min_rate = self.cfg.min_rate_hz;
        let (pos_age, vel_age) = (self.cfg.min_age_us, self.cfg.velocity_min_age_us);
        // A shadow takes part from the younger of its parts' ages (the velocity's
        // only with a velocity), each part from its own.
        let first_age = if velocity {
            pos_age.min(vel_age)
        } else {
            pos_age
        };
        let age = |s: &Shadow| s.t_us.saturating_sub(s.start_us);
        let old_enough = self.shadows[..n]
            .iter()
            .enumerate()
            .filter(|(_, s)| s.live && age(s) >= first_age && s.fed_at(min_rate));
        let parts = |sh: &Shadow| {
            self.residual_parts(sh, p, age(sh) >= pos_age, velocity && age(sh) >= vel_age)
        };
        // (index, (s_t, vertical part the larger)) of the compared shadow.
        let pick = match self.cfg.compare {
            ShadowCompare::Oldest => old_enough
                .min_by_key(|(_, s)| s.start_us)
                .map(|(i, sh)| (i, parts(sh))),
            ShadowCompare::Largest => old_enough.map(|(i, sh)| (i, parts(sh))).reduce(|a, b| {
                if b.1.0 > a.1.0 || a.1.0.is_nan() {
                    b
                } else {
                    a
                }
            }),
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
        p: &Vector3<f64>,
        positions: bool,
        velocity: bool,
    ) -> (f64, Part) {
        let (horizontal, vertical) = if positions {
            self.position_parts(sh, p)
        } else {
            (0.0, 0.0)
        };
        // The velocity part: (z_ve² + z_vn²)/2, z_vi² = (v_gnss,i − v_shadow,i)² /
        // (P_vv,i + attitude term + σ_vel²). A drag at v m/s puts v in it at
        // once, where the position part grows as v·t.
        // With M > 1 the residual is the mean of the last M fixes' (their GNSS
        // variance Σσ²/M²), the shadow's terms those of now: its error drifts
        // slowly over a window of 1–3 s.
        let velocity = match sh.velocity_residual_mean() {
            Some((r, s2)) if velocity => {
                let att = sh.attitude_velocity_var_m2_s2(&self.cfg);
                let z2 = |i: usize| r[i] * r[i] / (sh.cov[i][(1, 1)] + att[i] + s2);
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
        let r = p - sh.pos_enu_m;
        let g = [
            self.cfg.gnss_sigma_h_m.powi(2),
            self.cfg.gnss_sigma_h_m.powi(2),
            self.cfg.gnss_sigma_v_m.powi(2),
        ];
        let att = sh.attitude_position_var_m2(&self.cfg);
        let norm = |i: usize| r[i] * r[i] / (sh.cov[i][(0, 0)] + att[i] + g[i]);
        let horizontal = 0.5 * (norm(0) + norm(1));
        let mut sum = norm(2);
        let mut n = 1.0;
        if self.baro_n > 0 {
            let h = self.baro_sum_m / f64::from(self.baro_n);
            let rb = p.z - (h - sh.baro_bias_m);
            let sb = self.filter.config().baro_noise_m.powi(2) / f64::from(self.baro_n)
                + sh.baro_bias_var_m2
                + g[2];
            sum += rb * rb / sb;
            n += 1.0;
        }
        (horizontal, sum / n)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;

    const G: f64 = 9.80665;

    /// A level flight at constant velocity (1.5, 1, 0) m/s: IMU at `imu_hz`, fixes
    /// at 5 Hz with a deterministic ±0.5 m noise, baro at 10 Hz (ISA, home 1013.25 hPa).
    /// `drag` m/s along east from `onset_s` on.
    fn fly(
        secs: f64,
        imu_hz: u32,
        drag: f64,
        onset_s: f64,
        imu_until_s: f64,
    ) -> (Vec<Option<f64>>, Vec<InsStatus>) {
        fly_with(
            InsConfig::default(),
            secs,
            imu_hz,
            drag,
            onset_s,
            imu_until_s,
        )
    }

    /// The former design (two 12 s shadows, the oldest compared).
    /// A level, hovering IMU sample (specific force −g along body z) at `t_us`
    /// with heading `yaw_rad`.
    fn hover_sample(t_us: u64, yaw_rad: f64) -> ImuSample {
        ImuSample {
            t_us,
            specific_force_frd_m_s2: Vector3::new(0.0, 0.0, -G),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad,
        }
    }

    fn legacy() -> InsConfig {
        InsConfig::default().with_shadows(&InsShadowDesign::LEGACY)
    }

    fn fly_with(
        cfg: InsConfig,
        secs: f64,
        imu_hz: u32,
        drag: f64,
        onset_s: f64,
        imu_until_s: f64,
    ) -> (Vec<Option<f64>>, Vec<InsStatus>) {
        let (stats, status, _) = fly_full(cfg, secs, imu_hz, drag, onset_s, imu_until_s, false);
        (stats, status)
    }

    /// [`fly_with`], and with `doppler` each fix also carries the receiver's
    /// velocity (consistent with the drag, as the simulator's spoofer makes it,
    /// with a deterministic ±0.05 m/s noise); the check is returned too.
    fn fly_full(
        cfg: InsConfig,
        secs: f64,
        imu_hz: u32,
        drag: f64,
        onset_s: f64,
        imu_until_s: f64,
        doppler: bool,
    ) -> (Vec<Option<f64>>, Vec<InsStatus>, InsCheck) {
        let mut chk = InsCheck::new(cfg, NavConfig::default()).unwrap();
        let mut buf = SampleBuffer::default();
        let v = Vector3::new(1.5, 1.0, 0.0);
        let mut seed: u64 = 12345;
        let mut noise = || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1.0
        };
        let ticks = (secs * 5.0) as u64;
        let (mut stats, mut status) = (Vec::new(), Vec::new());
        let per_tick = (imu_hz / 5).max(1);
        for k in 1..=ticks {
            let t_us = k * 200_000;
            let t_s = t_us as f64 * 1e-6;
            if imu_hz >= 5 && t_s <= imu_until_s {
                for i in 1..=per_tick {
                    let ts = t_us - 200_000 + u64::from(i) * 200_000 / u64::from(per_tick);
                    buf.push_imu(hover_sample(ts, 0.0));
                }
            } else if imu_hz < 5 && t_s <= imu_until_s && k % u64::from(5 / imu_hz.max(1)) == 0 {
                buf.push_imu(hover_sample(t_us, 0.0));
            }
            buf.push_baro(BaroSample {
                t_us,
                pressure_hpa: 1013.25,
            });
            let mut p = v * t_s + Vector3::new(noise(), noise(), noise());
            let mut vel = GroundVelocity {
                en_m_s: [v.x + 0.1 * noise(), v.y + 0.1 * noise()],
                sigma_m_s: Some(0.1),
            };
            if t_s > onset_s {
                p.x += drag * (t_s - onset_s);
                vel.en_m_s[0] += drag;
            }
            let s = chk.tick(t_us, Some(&p), doppler.then_some(&vel), true, &mut buf);
            assert!(s.is_none_or(f64::is_finite));
            stats.push(s);
            status.push(chk.status());
        }
        (stats, status, chk)
    }

    #[test]
    fn with_the_doppler_a_drag_steps_the_statistic_at_its_onset() {
        let cfg = InsConfig::default();
        assert!(
            cfg.gnss_velocity,
            "the default design reads the fix's velocity"
        );
        let (nom, _, _) = fly_full(cfg, 60.0, 50, 0.0, 1e9, 1e9, true);
        let nominal_max = nom[70..].iter().flatten().fold(0.0f64, |a, &b| a.max(b));
        assert!(nominal_max < 4.0, "nominal max {nominal_max}");
        // 0.5 m/s from 30 s (tick 150): the first spoofed fix already shows it, where
        // the position part needs the drag to build up.
        let (drag, _, chk) = fly_full(cfg, 30.4, 50, 0.5, 30.0, 1e9, true);
        let at_onset = drag[151].unwrap();
        assert!(
            at_onset > 2.0 * nominal_max,
            "at the onset {at_onset}, nominal max {nominal_max}"
        );
        let (pos_only, _, _) = fly_full(cfg, 30.4, 50, 0.5, 30.0, 1e9, false);
        assert!(
            pos_only[151].unwrap() < nominal_max.max(2.0),
            "{:?}",
            pos_only[151]
        );
        // A velocity-part alarm is dated by the caller's run length, not the hinge.
        assert_eq!(chk.onset_estimate_us(), None);
        // Without the design's flag the velocity is ignored.
        let off = InsConfig {
            gnss_velocity: false,
            ..cfg
        };
        let (ignored, _, _) = fly_full(off, 30.4, 50, 0.5, 30.0, 1e9, true);
        assert_eq!(ignored, pos_only);
    }

    fn mean(xs: &[Option<f64>]) -> f64 {
        let v: Vec<f64> = xs.iter().flatten().copied().collect();
        assert!(!v.is_empty());
        v.iter().sum::<f64>() / v.len() as f64
    }

    #[test]
    fn nominal_flight_gives_a_stationary_statistic() {
        let (s, st) = fly(120.0, 50, 0.0, 1e9, 1e9);
        // Available from 12 s (tick 60) on.
        assert!(!st[50].is_available());
        assert!(st[70].is_available(), "{:?}", st[70]);
        let first = mean(&s[70..340]);
        let second = mean(&s[340..]);
        assert!(first < 2.0 && second < 2.0, "{first} {second}");
        assert!((first - second).abs() < 0.5, "{first} {second}");
    }

    #[test]
    fn a_one_metre_per_second_drag_moves_it() {
        let (nom, _) = fly(60.0, 50, 0.0, 1e9, 1e9);
        let (drag, _) = fly(60.0, 50, 1.0, 30.0, 1e9);
        let n = mean(&nom[200..300]);
        let d = mean(&drag[200..300]);
        assert!(d > 3.0 * n, "nominal {n}, dragged {d}");
    }

    #[test]
    fn longer_lived_shadows_keep_the_evidence_of_an_onset() {
        // A 1 m/s drag from 30 s: with 12 s shadows the compared shadow 10–20 s
        // after the onset started after it; with four 32 s shadows one started
        // before it (a larger normalised residual), and nominal stays near 1.
        let (nom, st) = fly(120.0, 50, 0.0, 1e9, 1e9);
        assert!(!st[50].is_available());
        assert!(st[70].is_available(), "{:?}", st[70]);
        let n = mean(&nom[70..]);
        assert!(n < 2.0, "{n}");
        let (short, _) = fly_with(legacy(), 60.0, 50, 1.0, 30.0, 1e9);
        let (long, _) = fly(60.0, 50, 1.0, 30.0, 1e9);
        let (s, l) = (mean(&short[200..250]), mean(&long[200..250]));
        assert!(
            l > 1.5 * s && l > 3.0 * n,
            "short {s}, long {l}, nominal {n}"
        );
    }

    /// A live shadow at rest, and hovering samples (f = −g along body z) at 50 Hz
    /// whose yaw follows `yaw(k)`.
    fn turn_var(yaw: impl Fn(u64) -> f64, cfg: &InsConfig) -> [f64; 3] {
        let mut sh = Shadow {
            live: true,
            ..Shadow::DEAD
        };
        let nav = NavConfig::default();
        for k in 1..=1_000u64 {
            let y = yaw(k);
            let s = hover_sample(k * 20_000, y);
            let (sy, cy) = y.sin_cos();
            sh.predict(&s, &specific_force_and_jacobian(&s), (sy, cy), &nav);
        }
        sh.attitude_position_var_m2(cfg)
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
        let cfg = InsConfig::default();
        // 20 s straight and level: no manoeuvre, no turn, nothing added.
        let straight = turn_var(|_| 0.7, &cfg);
        assert!(straight.iter().all(|v| v.abs() < 1e-9), "{straight:?}");
        // The same 20 s turning at 9°/s (half a turn): the body-fixed roll/pitch
        // error turns with the heading. M = ∬ (R(θ) − R(θ0)) dt² is of the order of
        // t² = 400 s², so its 1σ is ≈ g·0.1°·|M| — metres, not millimetres.
        let turning = turn_var(|k| 0.7 + (k as f64 * 0.02) * 9f64.to_radians(), &cfg);
        assert!(turning[0] > 1.0 && turning[1] > 1.0, "{turning:?}");
        assert_eq!(turning[2], 0.0, "level hover: no vertical part");
        // Without the considered σ's the term is off.
        let off = InsConfig {
            attitude_tilt_sigma_rad: 0.0,
            attitude_yaw_sigma_rad: 0.0,
            ..cfg
        };
        assert_eq!(turn_var(|k| k as f64 * 0.003, &off), [0.0; 3]);
    }

    #[test]
    fn the_onset_estimate_dates_a_drag_where_it_began() {
        // A 1 m/s drag along east from 30 s, the check run to 40 s: the hinge
        // fitted to the compared shadow's residual puts the onset within a
        // second of 30 s (a BOCPD run length dates the statistic's later shift).
        let mut chk = InsCheck::new(InsConfig::default(), NavConfig::default()).unwrap();
        let mut buf = SampleBuffer::default();
        let v = Vector3::new(1.5, 1.0, 0.0);
        for k in 1..=200u64 {
            let t_us = k * 200_000;
            for i in 1..=10u64 {
                buf.push_imu(hover_sample(t_us - 200_000 + i * 20_000, 0.0));
            }
            let t_s = t_us as f64 * 1e-6;
            // Deterministic ±0.3 m wobble instead of noise.
            let wobble = 0.3 * ((k as f64) * 1.7).sin();
            let mut p = v * t_s + Vector3::new(wobble, -wobble, 0.0);
            if t_s > 30.0 {
                p.x += t_s - 30.0;
            }
            chk.tick(t_us, Some(&p), None, true, &mut buf);
        }
        let t0 = chk.onset_estimate_us().unwrap() as f64 * 1e-6;
        assert!((t0 - 30.0).abs() <= 1.0, "onset estimate {t0} s");
    }

    #[test]
    fn without_imu_the_check_is_unavailable_and_nothing_is_nan() {
        let (s, st) = fly(20.0, 0, 0.0, 1e9, -1.0);
        assert!(s.iter().all(Option::is_none));
        assert_eq!(st[99], InsStatus::Unavailable("no IMU yet"));
    }

    #[test]
    fn a_stale_imu_makes_it_unavailable() {
        let (s, st) = fly(40.0, 50, 0.0, 1e9, 30.0);
        assert!(st[140].is_available());
        assert_eq!(st[160], InsStatus::Unavailable("IMU stale (> 0.5 s)"));
        assert!(s[160..].iter().all(Option::is_none));
    }

    /// The velocity part's residual: the mean of the last M fixes' (GNSS −
    /// shadow), with the GNSS variance of that mean Σσ²/M²; with M = 1 the fix
    /// alone, bit for bit (what tables without a window were calibrated on).
    #[test]
    fn the_velocity_residual_is_the_mean_of_the_last_m_fixes() {
        let mut sh = Shadow::DEAD;
        assert!(sh.velocity_residual_mean().is_none());
        for k in 0..7 {
            let x = f64::from(k);
            sh.push_velocity_residual([x, -x], 0.1 * (x + 1.0), 5);
        }
        let (mean, s2) = sh.velocity_residual_mean().unwrap();
        // The last five: k = 2..=6.
        assert!((mean[0] - 4.0).abs() < 1e-12 && (mean[1] + 4.0).abs() < 1e-12);
        let want: f64 = (2..=6)
            .map(|k| (0.1 * f64::from(k + 1)).powi(2))
            .sum::<f64>()
            / 25.0;
        assert!((s2 - want).abs() < 1e-15, "{s2} {want}");
        let mut one = Shadow::DEAD;
        one.push_velocity_residual([0.3, -0.7], 0.2, 1);
        one.push_velocity_residual([0.5, 0.25], 0.1, 1);
        let (mean, s2) = one.velocity_residual_mean().unwrap();
        assert_eq!(mean, [0.5, 0.25]);
        assert_eq!(s2.to_bits(), (0.1f64 * 0.1).to_bits());
    }

    /// A table written before the design stored the velocity window and its age
    /// loads as the fix alone compared from A, and writes neither back.
    #[test]
    fn a_design_without_the_velocity_fields_loads_as_before() {
        let old = r#"{"window_s": 32.0, "count": 4, "min_age_s": 6.0, "compare": "largest",
            "attitude_tilt_sigma_deg": 0.1, "attitude_yaw_sigma_deg": 1.0, "gnss_velocity": true}"#;
        let d: InsShadowDesign = serde_json::from_str(old).unwrap();
        assert_eq!((d.velocity_window, d.velocity_min_age_s), (1, None));
        let cfg = InsConfig::default().with_shadows(&d);
        assert_eq!(cfg.velocity_window, 1);
        assert_eq!(cfg.velocity_min_age_us, cfg.min_age_us);
        let back = serde_json::to_string(&d).unwrap();
        assert!(!back.contains("velocity_window") && !back.contains("velocity_min_age"));
        let shipped = InsConfig::default();
        assert_eq!(shipped.velocity_window, 5);
        assert_eq!(shipped.velocity_min_age_us, 1_000_000);
    }

    /// A 5 s cut of the IMU and the fixes in which the vehicle turns from
    /// (1.5, 1) to (−1.5, 1) m/s: the aided filter coasts over it at the old
    /// velocity, so the check re-aligns on the fixes after it (unavailable for
    /// `align_us`) instead of restarting shadows from the coasted state, whose
    /// velocity part would compare 3 m/s of the turn with the GNSS.
    #[test]
    fn after_a_cut_the_check_realigns_before_it_compares() {
        let mut chk = InsCheck::new(InsConfig::default(), NavConfig::default()).unwrap();
        let mut buf = SampleBuffer::default();
        let (v0, v1) = (Vector3::new(1.5, 1.0, 0.0), Vector3::new(-1.5, 1.0, 0.0));
        let (cut_from, cut_to) = (30.0, 35.0);
        let mut after = Vec::new();
        for k in 1..=300u64 {
            let t_us = k * 200_000;
            let t_s = t_us as f64 * 1e-6;
            if t_s > cut_from && t_s <= cut_to {
                continue;
            }
            for i in 1..=10u64 {
                buf.push_imu(hover_sample(t_us - 200_000 + i * 20_000, 0.0));
            }
            buf.push_baro(BaroSample {
                t_us,
                pressure_hpa: 1013.25,
            });
            // The turn happens inside the cut.
            let (p, v) = if t_s <= cut_from {
                (v0 * t_s, v0)
            } else {
                (v0 * cut_from + v1 * (t_s - cut_from), v1)
            };
            let vel = GroundVelocity {
                en_m_s: [v.x, v.y],
                sigma_m_s: Some(0.1),
            };
            let s = chk.tick(t_us, Some(&p), Some(&vel), true, &mut buf);
            if t_s > cut_to {
                after.push((t_s, s, chk.status()));
            }
        }
        let realigned = cut_to + 6.0;
        for (t_s, s, st) in &after {
            if *t_s < realigned {
                assert!(s.is_none() && !st.is_available(), "{t_s} s: {s:?} {st:?}");
            }
        }
        let compared: Vec<f64> = after.iter().filter_map(|(_, s, _)| *s).collect();
        assert!(
            compared.len() > 60,
            "available again after the re-alignment"
        );
        let max = compared.iter().fold(0.0f64, |a, &b| a.max(b));
        assert!(max < 4.0, "max {max} after the cut");
    }

    #[test]
    fn a_two_hertz_imu_is_too_slow() {
        let (s, st) = fly(30.0, 2, 0.0, 1e9, 1e9);
        assert!(s.iter().all(Option::is_none));
        assert!(
            st[100..]
                .iter()
                .all(|x| matches!(x, InsStatus::Unavailable(r) if r.starts_with("IMU"))),
            "{:?}",
            st[100]
        );
    }

    #[test]
    fn a_bursty_lossy_imu_starves_the_shadows_and_the_check_says_so() {
        // 50 Hz, but 60 % of the samples lost in every other 2 s window: the
        // last second is often at 50 Hz (available by the one-second rule) while
        // every shadow's life averaged 35 Hz, under the 40 Hz the statistic is
        // calibrated for.
        let cfg = InsConfig {
            min_rate_hz: 40,
            ..InsConfig::default()
        };
        let mut chk = InsCheck::new(cfg, NavConfig::default()).unwrap();
        let mut buf = SampleBuffer::default();
        let mut starved = 0;
        for k in 1..=600u64 {
            let t_us = k * 200_000;
            for i in 1..=10u64 {
                let ts = t_us - 200_000 + i * 20_000;
                let lossy_window = (ts / 2_000_000) % 2 == 0;
                if lossy_window && (ts / 20_000) % 5 < 3 {
                    continue;
                }
                buf.push_imu(hover_sample(ts, 0.0));
            }
            let p = Vector3::new(1.5, 1.0, 0.0) * (t_us as f64 * 1e-6);
            let s = chk.tick(t_us, Some(&p), None, true, &mut buf);
            if k > 100 {
                assert!(s.is_none(), "tick {k}: a statistic from starved shadows");
                starved += usize::from(
                    chk.status()
                        == InsStatus::Unavailable(
                            "IMU too slow over the inertial shadows' life (a lossy stream)",
                        ),
                );
            }
        }
        assert!(starved > 100, "said on {starved} ticks");
    }

    #[test]
    fn the_buffer_is_bounded() {
        let mut b = SampleBuffer::default();
        for t in 0..(MAX_SAMPLES_PER_TICK as u64 + 10) {
            b.push_baro(BaroSample {
                t_us: t,
                pressure_hpa: 1000.0,
            });
        }
        assert_eq!(b.drain_baro().count(), MAX_SAMPLES_PER_TICK);
        assert_eq!(b.dropped(), 10);
    }
}
