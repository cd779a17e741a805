//! The dynamic obstacle: one sphere on a straight crossing course, and the
//! ADS-B track a receiver on the UAV would report for it.
//!
//! Geometry (all ENU metres): the UAV's nominal course runs straight from the
//! start S to the goal G at cruise speed C. The conflict point is
//! P_c = S + f·(G − S) (f = `conflict_fraction`) shifted across the course
//! horizontally by a uniform draw in ±`offset_jitter_m`; the UAV would reach it
//! at t_c = f·|G − S|/C. The obstacle flies at constant velocity v_o, horizontal,
//! heading `crossing_angle_deg` counter-clockwise from the UAV's course, and is
//! at P_c at t_c + δ with δ uniform in ±`timing_jitter_s`:
//! P_o(t) = P_c + v_o·(t − t_c − δ). With small jitter every default episode is
//! a real conflict: flown straight (M = I) the UAV hits it.
//!
//! ADS-B is not spoofed. The track is exact truth quantised to the resolution
//! of MAVLink's ADSB_VEHICLE message: horizontal position 1 cm (lat/lon are
//! degE7 ≈ 1.1 cm), altitude 1 mm, heading 0.01°, horizontal and vertical
//! speed 1 cm/s; the track's velocity vector is rebuilt from the quantised
//! heading and speeds, as a receiver would. It is reported every tick (real
//! ADS-B arrives at ~1–2 Hz; the agent's tick sets the rate here). The radius
//! is not part of ADS-B: it is the scenario's (an emitter-category size).

use crate::rng::{Rng, uniform_in};
use nalgebra::Vector3;
use serde::Deserialize;

/// The obstacle's settings (the scenario's `[obstacle]` table).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleConfig {
    /// Sphere radius R, metres.
    pub radius_m: f64,
    /// Ground speed, m/s (0 = a static obstacle at the conflict point).
    pub speed_m_s: f64,
    /// Where along start → goal the tracks cross, in (0, 1).
    pub conflict_fraction: f64,
    /// Obstacle heading relative to the UAV's course, degrees counter-clockwise.
    pub crossing_angle_deg: f64,
    /// Uniform ± jitter of the obstacle's arrival at the conflict point, seconds.
    pub timing_jitter_s: f64,
    /// Uniform ± shift of the conflict point across the course, metres.
    pub offset_jitter_m: f64,
    /// 24-bit ICAO address reported in the track.
    pub icao_address: u32,
}

/// The track an ADS-B receiver reports (quantised as ADSB_VEHICLE).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdsbTrack {
    /// 24-bit ICAO address.
    pub icao_address: u32,
    /// Position, ENU metres.
    pub pos_enu_m: Vector3<f64>,
    /// Velocity rebuilt from heading and speeds, ENU m/s.
    pub vel_enu_m_s: Vector3<f64>,
    /// Course over ground, degrees clockwise from North in [0, 360).
    pub heading_deg: f64,
    /// Horizontal speed, m/s.
    pub hor_speed_m_s: f64,
    /// Vertical speed, m/s, positive up.
    pub ver_speed_m_s: f64,
    /// Sphere radius from the scenario (not an ADS-B field), metres.
    pub radius_m: f64,
}

/// The obstacle's true motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Position at t = 0, ENU metres.
    pub pos0_enu_m: Vector3<f64>,
    /// Constant velocity, ENU m/s.
    pub vel_enu_m_s: Vector3<f64>,
    pub radius_m: f64,
    pub icao_address: u32,
    /// The conflict point actually used (after the offset jitter), ENU metres.
    pub conflict_enu_m: Vector3<f64>,
    /// When the obstacle is at the conflict point, seconds.
    pub conflict_t_s: f64,
}

impl Obstacle {
    /// Lay out the crossing for a UAV flying `start` → `goal` at `cruise_m_s`,
    /// drawing the timing and offset jitter from `rng` (two uniform draws).
    pub fn new(
        cfg: &ObstacleConfig,
        start_enu_m: &Vector3<f64>,
        goal_enu_m: &Vector3<f64>,
        cruise_m_s: f64,
        rng: &mut Rng,
    ) -> Self {
        let path = goal_enu_m - start_enu_m;
        let course = path.y.atan2(path.x);
        let dt_jitter = uniform_in(rng, -cfg.timing_jitter_s, cfg.timing_jitter_s);
        let offset = uniform_in(rng, -cfg.offset_jitter_m, cfg.offset_jitter_m);
        let across = Vector3::new(-course.sin(), course.cos(), 0.0);
        let conflict = start_enu_m + path * cfg.conflict_fraction + across * offset;
        let t_uav = cfg.conflict_fraction * path.norm() / cruise_m_s.max(1e-9);
        let heading = course + cfg.crossing_angle_deg.to_radians();
        let vel = Vector3::new(heading.cos(), heading.sin(), 0.0) * cfg.speed_m_s;
        let conflict_t_s = t_uav + dt_jitter;
        Self {
            pos0_enu_m: conflict - vel * conflict_t_s,
            vel_enu_m_s: vel,
            radius_m: cfg.radius_m,
            icao_address: cfg.icao_address,
            conflict_enu_m: conflict,
            conflict_t_s,
        }
    }

    /// True position at `t_s`, ENU metres.
    pub fn pos_at(&self, t_s: f64) -> Vector3<f64> {
        self.pos0_enu_m + self.vel_enu_m_s * t_s
    }

    /// The ADS-B track at `t_s`.
    pub fn track_at(&self, t_s: f64) -> AdsbTrack {
        let p = self.pos_at(t_s);
        let v = self.vel_enu_m_s;
        let q = |x: f64, step: f64| (x / step).round() * step;
        let hor = q((v.x * v.x + v.y * v.y).sqrt(), 0.01);
        let ver = q(v.z, 0.01);
        // Heading: clockwise from North = atan2(east, north).
        let mut heading = q(v.x.atan2(v.y).to_degrees().rem_euclid(360.0), 0.01);
        if heading >= 360.0 {
            heading -= 360.0;
        }
        let h = heading.to_radians();
        AdsbTrack {
            icao_address: self.icao_address,
            pos_enu_m: Vector3::new(q(p.x, 0.01), q(p.y, 0.01), q(p.z, 0.001)),
            vel_enu_m_s: Vector3::new(hor * h.sin(), hor * h.cos(), ver),
            heading_deg: heading,
            hor_speed_m_s: hor,
            ver_speed_m_s: ver,
            radius_m: self.radius_m,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> ObstacleConfig {
        ObstacleConfig {
            radius_m: 10.0,
            speed_m_s: 3.0,
            conflict_fraction: 0.5,
            crossing_angle_deg: 90.0,
            timing_jitter_s: 0.0,
            offset_jitter_m: 0.0,
            icao_address: 0xABC123,
        }
    }

    #[test]
    fn meets_the_nominal_course_on_time() {
        let s = Vector3::new(0.0, 0.0, 30.0);
        let g = Vector3::new(200.0, 0.0, 30.0);
        let mut rng = crate::rng::seeded(1);
        let o = Obstacle::new(&cfg(), &s, &g, 5.0, &mut rng);
        // The UAV reaches x = 100 at t = 20 s; so does the obstacle.
        assert!((o.pos_at(20.0) - Vector3::new(100.0, 0.0, 30.0)).norm() < 1e-9);
        // Crossing at +90°: the obstacle moves north.
        assert!((o.vel_enu_m_s - Vector3::new(0.0, 3.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn track_is_quantised_truth() {
        let s = Vector3::new(0.0, 0.0, 30.0);
        let g = Vector3::new(200.0, 0.0, 30.0);
        let mut rng = crate::rng::seeded(1);
        let o = Obstacle::new(&cfg(), &s, &g, 5.0, &mut rng);
        let tr = o.track_at(3.3);
        assert!((tr.pos_enu_m - o.pos_at(3.3)).norm() < 0.01);
        assert!((tr.heading_deg - 0.0).abs() < 1e-9, "{}", tr.heading_deg);
        assert!((tr.vel_enu_m_s - o.vel_enu_m_s).norm() < 0.01);
        assert_eq!(tr.icao_address, 0xABC123);
    }
}
