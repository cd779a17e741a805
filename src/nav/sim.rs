//! Test generator: a deterministic multirotor-like flight with the simulator's
//! discretisation (eq 8: velocity piecewise constant per 0.2 s tick,
//! v_{k+1} = v_k + a_k·T, p_{k+1} = p_k + v_{k+1}·T), ten IMU samples per tick
//! that all carry the tick's mean acceleration a_k, attitude = thrust tilt + yaw
//! along the course, FRD specific force f = Cᵀ·T_ned←enu·(a − g + b + w),
//! GNSS at 5 Hz (tick ends) and ISA baro at 50 Hz; the published attitude may
//! carry a constant per-flight error (the simulator's model, `docs/sensors.md`).

use super::{BaroSample, G0_M_S2, GnssFix, ImuSample, dcm_ned_frd};
use driftguard_sitl::rng::{Rng, gaussian, seeded, uniform_in};
use nalgebra::Vector3;

/// Tick, µs.
pub const TICK_US: u64 = 200_000;
/// IMU samples per tick.
pub const IMU_PER_TICK: u64 = 10;
/// Reference (home) pressure, hPa.
pub const P_HOME_HPA: f64 = 1013.25;

/// What the generator draws.
#[derive(Debug, Clone, Copy)]
pub struct FlightCfg {
    pub ticks: usize,
    /// σ of the level-frame accelerometer bias per axis, m/s² (0 = none).
    pub bias_sigma_m_s2: f64,
    /// VRW, m/s/√s (0 = none).
    pub vrw: f64,
    /// GNSS 1σ horizontal / vertical, m (0 = exact).
    pub gnss_h_m: f64,
    pub gnss_v_m: f64,
    /// GNSS velocity 1σ, m/s, if the fixes carry velocity.
    pub gnss_vel_m_s: Option<f64>,
    /// Baro white noise, hPa, and drift-rate σ, m/s (0 = none).
    pub baro_noise_hpa: f64,
    pub baro_drift_sigma_m_s: f64,
    /// σ of the published roll/pitch and yaw errors, deg, constant per flight
    /// (drawn from their own stream, so a flight without them keeps its bytes).
    pub attitude_sigma_deg: (f64, f64),
}

impl FlightCfg {
    pub fn nominal(ticks: usize) -> Self {
        Self {
            ticks,
            bias_sigma_m_s2: 0.01,
            vrw: 0.02,
            gnss_h_m: 2.5,
            gnss_v_m: 4.0,
            gnss_vel_m_s: None,
            baro_noise_hpa: 0.1,
            baro_drift_sigma_m_s: 0.002,
            attitude_sigma_deg: (0.0, 0.0),
        }
    }

    pub fn exact(ticks: usize) -> Self {
        Self {
            ticks,
            bias_sigma_m_s2: 0.0,
            vrw: 0.0,
            gnss_h_m: 0.0,
            gnss_v_m: 0.0,
            gnss_vel_m_s: None,
            baro_noise_hpa: 0.0,
            baro_drift_sigma_m_s: 0.0,
            attitude_sigma_deg: (0.0, 0.0),
        }
    }
}

/// One input event, in arrival order.
#[derive(Debug, Clone, Copy)]
pub enum Event {
    Imu(ImuSample),
    Baro(BaroSample),
    Gnss(GnssFix),
}

/// Truth at a tick end.
#[derive(Debug, Clone, Copy)]
pub struct Truth {
    pub t_us: u64,
    pub pos: Vector3<f64>,
    pub vel: Vector3<f64>,
}

pub struct Flight {
    /// The fix (+ baro) to initialise from, at t0.
    pub init_fix: GnssFix,
    pub init_baro: BaroSample,
    pub events: Vec<Event>,
    /// truth[0] at t0, truth[k] at the end of tick k−1.
    pub truth: Vec<Truth>,
    pub bias: Vector3<f64>,
    /// Published − true (roll, pitch, yaw), rad.
    pub attitude_error: Vector3<f64>,
}

pub const T0_US: u64 = 1_000_000;

fn pressure_hpa(h_m: f64) -> f64 {
    P_HOME_HPA * (1.0 - 2.25577e-5 * h_m).powf(5.25588)
}

fn gnss(rng: &mut Rng, cfg: &FlightCfg, t_us: u64, p: &Vector3<f64>, v: &Vector3<f64>) -> GnssFix {
    let n = Vector3::new(
        cfg.gnss_h_m * gaussian(rng),
        cfg.gnss_h_m * gaussian(rng),
        cfg.gnss_v_m * gaussian(rng),
    );
    let vel = cfg
        .gnss_vel_m_s
        .map(|s| v + Vector3::new(s * gaussian(rng), s * gaussian(rng), s * gaussian(rng)));
    GnssFix {
        t_us,
        pos_enu_m: p + n,
        vel_enu_m_s: vel,
        h_acc_m: cfg.gnss_h_m,
        v_acc_m: cfg.gnss_v_m,
        vel_acc_m_s: cfg.gnss_vel_m_s.unwrap_or(0.0),
    }
}

/// Generates a flight: climb to ~20 m, then legs of 20 s with a new random
/// course (turns of 30–150°), speed 2–8 m/s and climb rate, |Δv| ≤ 0.4 m/s per
/// tick (2 m/s²), height kept within 5–80 m.
pub fn flight(seed: u64, cfg: &FlightCfg) -> Flight {
    let mut rng = seeded(seed);
    let mut noise = seeded(seed ^ 0x005e_ed0f_0b5e);
    let bias = Vector3::new(
        cfg.bias_sigma_m_s2 * gaussian(&mut rng),
        cfg.bias_sigma_m_s2 * gaussian(&mut rng),
        cfg.bias_sigma_m_s2 * gaussian(&mut rng),
    );
    let drift_rate = cfg.baro_drift_sigma_m_s * gaussian(&mut rng);
    let mut att_rng = seeded(seed ^ 0x0a77_1700_de00);
    let (st, sy) = (
        cfg.attitude_sigma_deg.0.to_radians(),
        cfg.attitude_sigma_deg.1.to_radians(),
    );
    let attitude_error = Vector3::new(
        st * gaussian(&mut att_rng),
        st * gaussian(&mut att_rng),
        sy * gaussian(&mut att_rng),
    );
    let t_s = TICK_US as f64 * 1e-6;
    let dt_imu = t_s / IMU_PER_TICK as f64;
    let mut p = Vector3::zeros();
    let mut v = Vector3::<f64>::zeros();
    let mut course = uniform_in(&mut rng, 0.0, std::f64::consts::TAU);
    let mut cmd = Vector3::new(0.0, 0.0, 2.0);
    let mut yaw = std::f64::consts::FRAC_PI_2 - course;
    let baro = |noise: &mut Rng, t_us: u64, h: f64| BaroSample {
        t_us,
        pressure_hpa: pressure_hpa(h + drift_rate * (t_us - T0_US) as f64 * 1e-6)
            + cfg.baro_noise_hpa * gaussian(noise),
    };
    let init_fix = gnss(&mut noise, cfg, T0_US, &p, &v);
    let init_baro = baro(&mut noise, T0_US, p.z);
    let mut events = Vec::with_capacity(cfg.ticks * 21);
    let mut truth = vec![Truth {
        t_us: T0_US,
        pos: p,
        vel: v,
    }];
    for k in 0..cfg.ticks {
        if k >= 50 && k % 100 == 50 {
            let turn = uniform_in(&mut rng, 30f64.to_radians(), 150f64.to_radians());
            course += if gaussian(&mut rng) > 0.0 {
                turn
            } else {
                -turn
            };
            let speed = uniform_in(&mut rng, 2.0, 8.0);
            let mut climb = uniform_in(&mut rng, -1.5, 1.5);
            if p.z < 10.0 {
                climb = climb.abs();
            } else if p.z > 70.0 {
                climb = -climb.abs();
            }
            cmd = Vector3::new(speed * course.cos(), speed * course.sin(), climb);
        }
        if (p.z < 5.0 && cmd.z < 0.0 && k >= 50) || (p.z > 80.0 && cmd.z > 0.0) {
            cmd.z = 0.0;
        }
        let mut dv = cmd - v;
        if dv.norm() > 0.4 {
            dv *= 0.4 / dv.norm();
        }
        let a = dv / t_s;
        let v_next = v + dv;
        let p_next = p + v_next * t_s;
        // attitude: thrust along the specific force, yaw along the course
        let mean_v = v + v_next;
        if mean_v.xy().norm() > 0.5 {
            yaw = mean_v.x.atan2(mean_v.y); // heading from north (NED yaw)
        }
        let f_enu = a - Vector3::new(0.0, 0.0, -G0_M_S2);
        let f_ned = Vector3::new(f_enu.y, f_enu.x, -f_enu.z);
        let up = -f_ned / f_ned.norm(); // body-down axis in NED is −f̂
        let (sy, cy) = yaw.sin_cos();
        // u = Rz(ψ)ᵀ · up
        let u = Vector3::new(cy * up.x + sy * up.y, -sy * up.x + cy * up.y, up.z);
        let roll = (-u.y).clamp(-1.0, 1.0).asin();
        let pitch = u.x.atan2(u.z);
        let c = dcm_ned_frd(roll, pitch, yaw);
        let t_k = T0_US + k as u64 * TICK_US;
        for i in 0..IMU_PER_TICK {
            let t_us = t_k + (i + 1) * (TICK_US / IMU_PER_TICK);
            let w = Vector3::new(
                gaussian(&mut noise),
                gaussian(&mut noise),
                gaussian(&mut noise),
            ) * (cfg.vrw / dt_imu.sqrt());
            let m_enu = f_enu + bias + w;
            let m_ned = Vector3::new(m_enu.y, m_enu.x, -m_enu.z);
            events.push(Event::Imu(ImuSample {
                t_us,
                specific_force_frd_m_s2: c.transpose() * m_ned,
                roll_rad: roll + attitude_error.x,
                pitch_rad: pitch + attitude_error.y,
                yaw_rad: yaw + attitude_error.z,
            }));
            let frac = (i + 1) as f64 / IMU_PER_TICK as f64;
            let h = p.z + frac * (p_next.z - p.z);
            events.push(Event::Baro(baro(&mut noise, t_us, h)));
        }
        v = v_next;
        p = p_next;
        let t_end = t_k + TICK_US;
        events.push(Event::Gnss(gnss(&mut noise, cfg, t_end, &p, &v)));
        truth.push(Truth {
            t_us: t_end,
            pos: p,
            vel: v,
        });
    }
    Flight {
        init_fix,
        init_baro,
        events,
        truth,
        bias,
        attitude_error,
    }
}
