//! Vehicle kinematics: P_{t+1} = P_t + dt·ū (paper eq 8) under the paper's
//! "kinematic constraints" on speed, climb rate, yaw rate and flight-path angle.
//!
//! The commanded velocity is tracked as closely as the limits allow, applied
//! in this order each tick:
//! 1. speed: |v| ≤ `speed_m_s` (scaled down, direction kept);
//! 2. flight-path angle: |atan2(v_up, |v_h|)| ≤ `flight_path_angle_deg`
//!    (the vector is tilted toward the horizontal, its speed kept);
//! 3. climb rate: |v_up| ≤ `climb_rate_m_s`;
//! 4. yaw rate: the horizontal course turns toward the commanded one by at
//!    most `yaw_rate_deg_s`·dt per tick (the horizontal speed is kept).
//!    Below 0.05 m/s of commanded horizontal speed the course is held.
//!
//! There is no acceleration limit: the speed along the course follows the
//! command within one tick. Positions ENU metres, velocities ENU m/s.

use nalgebra::Vector3;
use serde::Deserialize;

/// Below this commanded horizontal speed the course is held, m/s.
const HOLD_COURSE_BELOW_M_S: f64 = 0.05;

/// The kinematic limits (the scenario's `[limits]` table).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleLimits {
    /// Largest speed, m/s.
    pub speed_m_s: f64,
    /// Largest climb or sink rate, m/s.
    pub climb_rate_m_s: f64,
    /// Largest course (yaw) rate, degrees per second.
    pub yaw_rate_deg_s: f64,
    /// Largest flight-path (pitch) angle above or below the horizontal, degrees.
    pub flight_path_angle_deg: f64,
}

/// The vehicle's true kinematic state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vehicle {
    /// Position, ENU metres.
    pub pos_enu_m: Vector3<f64>,
    /// Velocity flown during the last tick, ENU m/s.
    pub vel_enu_m_s: Vector3<f64>,
    /// Horizontal course, radians counter-clockwise from East (ENU atan2(n, e)).
    pub course_rad: f64,
}

impl Vehicle {
    /// At rest at `pos_enu_m`, its course pointing at `toward_enu_m`.
    pub fn at_rest(pos_enu_m: Vector3<f64>, toward_enu_m: Vector3<f64>) -> Self {
        let d = toward_enu_m - pos_enu_m;
        let course_rad = if d.x.abs() + d.y.abs() > 0.0 {
            d.y.atan2(d.x)
        } else {
            0.0
        };
        Self {
            pos_enu_m,
            vel_enu_m_s: Vector3::zeros(),
            course_rad,
        }
    }

    /// The velocity the limits allow for `cmd` this tick (does not move).
    pub fn achievable(
        &self,
        cmd: &Vector3<f64>,
        limits: &VehicleLimits,
        dt_s: f64,
    ) -> Vector3<f64> {
        let cmd = if cmd.iter().all(|x| x.is_finite()) {
            *cmd
        } else {
            Vector3::zeros()
        };
        // 1. speed
        let mut v = crate::flow::clip_speed(cmd, limits.speed_m_s);
        // 2. flight-path angle, speed kept
        let speed = v.norm();
        let mut vh = (v.x * v.x + v.y * v.y).sqrt();
        let gamma_max = limits.flight_path_angle_deg.to_radians();
        if speed > 0.0 && v.z.abs().atan2(vh) > gamma_max {
            let new_vh = speed * gamma_max.cos();
            let new_vz = speed * gamma_max.sin() * v.z.signum();
            if vh > 1e-12 {
                v.x *= new_vh / vh;
                v.y *= new_vh / vh;
            } else {
                // Purely vertical command: tilt along the current course.
                let (s, c) = self.course_rad.sin_cos();
                v.x = new_vh * c;
                v.y = new_vh * s;
            }
            v.z = new_vz;
            vh = new_vh;
        }
        // 3. climb rate
        v.z = v.z.clamp(-limits.climb_rate_m_s, limits.climb_rate_m_s);
        // 4. yaw rate on the horizontal course
        if vh >= HOLD_COURSE_BELOW_M_S {
            let want = v.y.atan2(v.x);
            let max_turn = limits.yaw_rate_deg_s.to_radians() * dt_s;
            let turn = wrap_pi(want - self.course_rad).clamp(-max_turn, max_turn);
            let course = self.course_rad + turn;
            let (s, c) = course.sin_cos();
            v.x = vh * c;
            v.y = vh * s;
        } else {
            v.x = 0.0;
            v.y = 0.0;
        }
        v
    }

    /// Fly `cmd` for `dt_s` within the limits (eq 8).
    pub fn step(&mut self, cmd: &Vector3<f64>, limits: &VehicleLimits, dt_s: f64) {
        let v = self.achievable(cmd, limits, dt_s);
        if v.x * v.x + v.y * v.y >= HOLD_COURSE_BELOW_M_S * HOLD_COURSE_BELOW_M_S {
            self.course_rad = v.y.atan2(v.x);
        }
        self.vel_enu_m_s = v;
        self.pos_enu_m += v * dt_s;
    }
}

/// Wrap an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let mut x = a % tau;
    if x > std::f64::consts::PI {
        x -= tau;
    } else if x <= -std::f64::consts::PI {
        x += tau;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> VehicleLimits {
        VehicleLimits {
            speed_m_s: 8.0,
            climb_rate_m_s: 3.0,
            yaw_rate_deg_s: 45.0,
            flight_path_angle_deg: 30.0,
        }
    }

    #[test]
    fn eq8_within_limits_is_exact() {
        let mut v = Vehicle::at_rest(Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0));
        v.step(&Vector3::new(5.0, 0.0, 1.0), &limits(), 0.2);
        assert!((v.pos_enu_m - Vector3::new(1.0, 0.0, 0.2)).norm() < 1e-12);
    }

    #[test]
    fn speed_climb_and_path_angle_limits() {
        let v = Vehicle::at_rest(Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0));
        let a = v.achievable(&Vector3::new(20.0, 0.0, 0.0), &limits(), 0.2);
        assert!((a.norm() - 8.0).abs() < 1e-9);
        // Steep climb: path angle limited to 30°, then the climb rate to 3 m/s.
        let a = v.achievable(&Vector3::new(1.0, 0.0, 6.0), &limits(), 0.2);
        let angle = a.z.atan2((a.x * a.x + a.y * a.y).sqrt()).to_degrees();
        assert!(angle <= 30.0 + 1e-9, "{angle}");
        assert!(a.z <= 3.0 + 1e-12);
    }

    #[test]
    fn yaw_rate_limits_turns() {
        let mut v = Vehicle::at_rest(Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0));
        // Command straight north: the course may turn 45°/s · 0.2 s = 9° per tick.
        v.step(&Vector3::new(0.0, 5.0, 0.0), &limits(), 0.2);
        assert!((v.course_rad.to_degrees() - 9.0).abs() < 1e-9);
        for _ in 0..20 {
            v.step(&Vector3::new(0.0, 5.0, 0.0), &limits(), 0.2);
        }
        assert!((v.course_rad.to_degrees() - 90.0).abs() < 1e-9);
    }

    #[test]
    fn wrap() {
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
    }
}
