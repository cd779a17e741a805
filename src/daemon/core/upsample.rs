//! ODOMETRY for PX4 between ticks: PX4's EKF2 wants external vision at 30–50 Hz, the
//! companion's estimate comes once per GNSS tick (5 Hz). While an ExternalNav stream
//! runs to a PX4 vehicle ([`OdometryFrames::Px4`]), each tick's ODOMETRY (`extnav.rs`)
//! is the base, and every IMU sample after it propagates the estimate by strapdown on
//! the autopilot's attitude:
//!
//! a_NED = R_nb(φ, θ, ψ) · f_FRD + (0, 0, g),   v ← v + a·dt,   p ← p + v·dt + a·dt²/2,
//!
//! with dt the time between consecutive IMU samples by their own stamps (the IMU's
//! stamps may be on another clock than the fixes', so only their differences are used:
//! the base is the IMU stamp last seen when the tick's ODOMETRY went), the σ of the
//! tick kept, and one ODOMETRY sent (in PX4's frames, the tick's reset counter,
//! `time_usec` = the tick's time + the IMU time since) when at least
//! [`MIN_INTERVAL_US`] of IMU time has passed since the previous one and the next tick's
//! is not due within half that (by the last two ticks' interval): with the 50 Hz IMU
//! the monitor asks for, 50 Hz. The accelerometer bias is not taken out (over one 0.2 s tick
//! a 0.05 m/s² bias moves the position by 1 mm); the next tick replaces the propagation.
//! Nothing happens for ArduPilot (its EKF3 takes the tick's rate), without an attitude
//! yet, or when the stream stops.

use super::{Brain, Core};
use crate::link::frame::Outbox;
use crate::link::vocab::{AttitudeRecord, ExternalNavNed, OdometryFrames, Telemetry};
use crate::time::MonitorUs;

/// The shortest time between two ODOMETRY messages (µs): at most 60 Hz.
pub const MIN_INTERVAL_US: u64 = 16_667;
/// Standard gravity, m/s².
const G_M_S2: f64 = 9.806_65;
/// The longest propagation (µs): past 1 s without a tick the stream waits for the next.
const MAX_PROPAGATION_US: u64 = 1_000_000;

/// The propagation's state. Times are the IMU's own stamps (µs), compared with each
/// other only.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Upsampler {
    /// The estimate propagated so far, and the IMU stamp it is at.
    state: Option<(ExternalNavNed, u64)>,
    /// The tick's estimate time and the IMU stamp when it went.
    base: Option<(u64, u64)>,
    /// The latest attitude.
    attitude: Option<AttitudeRecord>,
    /// The latest IMU sample's stamp.
    last_imu_us: Option<u64>,
    /// The IMU stamp when the latest ODOMETRY went.
    sent_us: u64,
    /// The time between the last two ticks' estimates (µs): no propagated ODOMETRY
    /// goes within half of [`MIN_INTERVAL_US`] of the next tick's, which PX4 would
    /// take in place of the tick's corrected one.
    tick_interval_us: Option<u64>,
}

/// R_nb · f for roll φ, pitch θ, yaw ψ (body FRD to NED, ZYX Euler angles).
fn body_to_ned(att: &AttitudeRecord, f: [f64; 3]) -> [f64; 3] {
    let (sr, cr) = att.roll_rad.sin_cos();
    let (sp, cp) = att.pitch_rad.sin_cos();
    let (sy, cy) = att.yaw_rad.sin_cos();
    [
        cp * cy * f[0] + (sr * sp * cy - cr * sy) * f[1] + (cr * sp * cy + sr * sy) * f[2],
        cp * sy * f[0] + (sr * sp * sy + cr * cy) * f[1] + (cr * sp * sy - sr * cy) * f[2],
        -sp * f[0] + sr * cp * f[1] + cr * cp * f[2],
    ]
}

impl<B: Brain> Core<B> {
    /// The tick's ODOMETRY `ned` went: the base of the propagation (PX4), at the
    /// latest IMU stamp (none yet: the next sample sets it and propagates nothing).
    pub(super) fn upsample_base(&mut self, _now: MonitorUs, ned: &ExternalNavNed) {
        if self.odometry_frames != OdometryFrames::Px4 {
            return;
        }
        if let Some((previous_t_us, _)) = self.upsample.base {
            let interval = ned.time_us.saturating_sub(previous_t_us);
            self.upsample.tick_interval_us =
                (interval > 0 && interval <= MAX_PROPAGATION_US).then_some(interval);
        }
        match self.upsample.last_imu_us {
            Some(at) => {
                self.upsample.state = Some((*ned, at));
                self.upsample.base = Some((ned.time_us, at));
                self.upsample.sent_us = at;
            }
            None => {
                self.upsample.state = None;
                self.upsample.base = None;
            }
        }
    }

    /// An inertial sample: an ATTITUDE is kept, an IMU sample propagates the
    /// estimate by the time since the previous sample and, when due, sends it.
    pub(super) fn upsample_sample(&mut self, _now: MonitorUs, t: &Telemetry, out: &mut Outbox) {
        if self.odometry_frames != OdometryFrames::Px4 || !self.extnav.active {
            self.upsample.state = None;
            return;
        }
        let (f, stamp) = match t {
            Telemetry::Attitude(a) => {
                self.upsample.attitude = Some(*a);
                return;
            }
            Telemetry::Imu(i) => (i.specific_force_frd_m_s2, i.time_us.as_us()),
            _ => return,
        };
        let previous = self.upsample.last_imu_us.replace(stamp);
        let (Some((mut est, at_us)), Some(att), Some((base_t_us, base_imu_us)), Some(_)) = (
            self.upsample.state,
            self.upsample.attitude,
            self.upsample.base,
            previous,
        ) else {
            return;
        };
        if stamp <= at_us || stamp.saturating_sub(base_imu_us) > MAX_PROPAGATION_US {
            return;
        }
        let dt = (stamp - at_us) as f64 * 1e-6;
        let mut a = body_to_ned(&att, f);
        a[2] += G_M_S2;
        for (k, a_k) in a.iter().enumerate() {
            est.pos_ned_m[k] += est.vel_ned_m_s[k] * dt + 0.5 * a_k * dt * dt;
            est.vel_ned_m_s[k] += a_k * dt;
        }
        est.time_us = base_t_us + (stamp - base_imu_us);
        self.upsample.state = Some((est, stamp));
        let next_tick_near = self
            .upsample
            .tick_interval_us
            .is_some_and(|i| est.time_us + MIN_INTERVAL_US / 2 >= base_t_us + i);
        if stamp.saturating_sub(self.upsample.sent_us) < MIN_INTERVAL_US || next_tick_near {
            return;
        }
        match out.odometry(&est, OdometryFrames::Px4) {
            Ok(()) => {
                self.stats.odometry_sent += 1;
                self.upsample.sent_us = stamp;
            }
            Err(e) => {
                self.stats.odometry_skipped += 1;
                tracing::debug!(%e, "propagated ODOMETRY not sent");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_at_rest_is_no_acceleration_and_yaw_rotates_forward_into_ned() {
        let level = AttitudeRecord {
            time_us: crate::time::VehicleUs::ZERO,
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: 0.0,
        };
        let a = body_to_ned(&level, [0.0, 0.0, -G_M_S2]);
        assert!((a[2] + G_M_S2).abs() < 1e-12 && a[0].abs() < 1e-12);
        let east = AttitudeRecord {
            yaw_rad: std::f64::consts::FRAC_PI_2,
            ..level
        };
        let a = body_to_ned(&east, [1.0, 0.0, 0.0]);
        assert!(a[0].abs() < 1e-12 && (a[1] - 1.0).abs() < 1e-12, "{a:?}");
    }
}
