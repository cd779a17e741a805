//! The estimator's source: ExternalNav estimates from the companion
//! (ODOMETRY, VISION_POSITION_ESTIMATE), the one-shot
//! MAV_CMD_EXTERNAL_POSITION_ESTIMATE reset, the EKF source set, and a
//! STATUSTEXT on each change of the estimator's aiding.
//!
//! Estimates are ENU about home once read (the messages carry NED) and go to
//! [`World::set_external_nav`](crate::world::World::set_external_nav) at the world time of receipt; a non-finite
//! field, a frame we do not read or a bad quaternion drops the estimate and
//! counts it in [`Counters::extnav_rejected`](super::Counters::extnav_rejected).
//! With the parameters of a vehicle not configured for ExternalNav (VISO_TYPE = 0,
//! or EK3_SRC2_POSXY ≠ 6) valid estimates are ignored and counted in
//! [`Counters::extnav_ignored`](super::Counters::extnav_ignored): source set 2 then
//! dead-reckons, as the switch on such a vehicle leaves the EKF nothing to
//! navigate on. As PX4 the same estimates obey EKF2's rules instead (EKF2_EV_CTRL,
//! the rate gate, EKF2_GPS_CTRL, EKF2_NOAID_TOUT: see `ekf2`). The one-shot
//! MAV_CMD_EXTERNAL_POSITION_ESTIMATE (EKF3 `setLatLng`) does not depend on them.

use super::messages::{self, MavMessage};
use super::{Autopilot, AutopilotKind};
use crate::geo::Geodetic;
use crate::world::{Aiding, EXTNAV_FRESH_S, ExternalNav, Source};
use mavlink::dialects::all as dialect;
use nalgebra::Vector3;

impl Autopilot {
    /// An estimate for the estimator's ExternalNav source, ENU about home, valid now
    /// (lockstep: the world time at receipt; the latency is zero, and the world
    /// carries the estimate forward by its velocity over its age at each tick).
    fn take_extnav(&mut self, pos_enu_m: Vector3<f64>, vel_enu_m_s: Vector3<f64>) {
        if !(pos_enu_m.iter().chain(vel_enu_m_s.iter())).all(|x| x.is_finite()) {
            self.counters.extnav_rejected += 1;
            return;
        }
        if self.kind == AutopilotKind::Px4 && !self.ev_rate_ok() {
            return;
        }
        if !self.extnav_configured() {
            self.counters.extnav_ignored += 1;
            return;
        }
        self.fuse_extnav(pos_enu_m, vel_enu_m_s);
    }

    /// Hand a (finite) estimate to the world's ExternalNav source now, counted.
    fn fuse_extnav(&mut self, pos_enu_m: Vector3<f64>, vel_enu_m_s: Vector3<f64>) {
        self.counters.extnav += 1;
        self.world.set_external_nav(ExternalNav {
            t_s: self.world.observation().t_s,
            pos_enu_m,
            vel_enu_m_s,
        });
    }

    /// Do the parameters let the estimator fuse the companion's estimates, as
    /// ArduPilot's would: VISO_TYPE ≠ 0 (an AP_VisualOdom backend reads ODOMETRY
    /// and VISION_*) and EK3_SRC2_POSXY = 6 (source set 2's horizontal position
    /// is ExternalNav)? Otherwise source set 2 dead-reckons whatever arrives.
    /// As PX4: EKF2_EV_CTRL fuses the horizontal position (see `ekf2`).
    fn extnav_configured(&self) -> bool {
        if self.kind == AutopilotKind::Px4 {
            return self.ev_configured();
        }
        let p = self.params();
        p.get("VISO_TYPE").is_some_and(|v| v != 0.0) && p.get("EK3_SRC2_POSXY") == Some(6.0)
    }

    /// VISION_SPEED_ESTIMATE, NED: kept (ENU) with its time of receipt as the
    /// velocity of the next VISION_POSITION_ESTIMATE while fresh; a non-finite
    /// velocity is dropped and counted.
    pub(super) fn vision_speed(&mut self, v: &dialect::VISION_SPEED_ESTIMATE_DATA) {
        let vel = Vector3::new(f64::from(v.y), f64::from(v.x), -f64::from(v.z));
        if vel.iter().all(|x| x.is_finite()) {
            self.vision_speed = Some((vel, self.world.observation().t_s));
        } else {
            self.counters.extnav_rejected += 1;
        }
    }

    /// VISION_POSITION_ESTIMATE, NED about home: an ExternalNav estimate with
    /// the last VISION_SPEED_ESTIMATE's velocity if that is at most
    /// [`EXTNAV_FRESH_S`] old, else zero velocity.
    pub(super) fn vision_position(&mut self, v: &dialect::VISION_POSITION_ESTIMATE_DATA) {
        let t_s = self.world.observation().t_s;
        let vel = match self.vision_speed {
            Some((vel, t)) if t_s - t <= EXTNAV_FRESH_S => vel,
            _ => Vector3::zeros(),
        };
        let pos = Vector3::new(f64::from(v.y), f64::from(v.x), -f64::from(v.z));
        self.take_extnav(pos, vel);
    }

    /// ODOMETRY from the companion, read as ArduPilot reads it: the pose NED about
    /// the origin (home, in this SITL), labelled MAV_FRAME_LOCAL_FRD (ArduPilot's
    /// label) or MAV_FRAME_LOCAL_NED (PX4's); the velocity in MAV_FRAME_BODY_FRD
    /// rotated into NED by `q` (ArduPilot), or already NED in MAV_FRAME_LOCAL_NED
    /// (PX4). Other frames, a non-unit or NaN quaternion for a body velocity, and
    /// non-finite fields are dropped and counted.
    pub(super) fn odometry(&mut self, o: &dialect::ODOMETRY_DATA) {
        use dialect::MavFrame as F;
        let pose_ok = matches!(o.frame_id, F::MAV_FRAME_LOCAL_FRD | F::MAV_FRAME_LOCAL_NED);
        let v = Vector3::new(f64::from(o.vx), f64::from(o.vy), f64::from(o.vz));
        let vel_ned = match o.child_frame_id {
            F::MAV_FRAME_LOCAL_NED => Some(v),
            F::MAV_FRAME_BODY_FRD => {
                let [w, x, y, z] = o.q.map(f64::from);
                let n = (w * w + x * x + y * y + z * z).sqrt();
                if n.is_finite() && (n - 1.0).abs() < 1e-3 {
                    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                        w, x, y, z,
                    ));
                    Some(q * v)
                } else {
                    None
                }
            }
            _ => None,
        };
        let (true, Some(vel_ned)) = (pose_ok, vel_ned) else {
            self.counters.extnav_rejected += 1;
            return;
        };
        let pos = Vector3::new(f64::from(o.y), f64::from(o.x), -f64::from(o.z));
        let vel = Vector3::new(vel_ned.y, vel_ned.x, -vel_ned.z);
        self.take_extnav(pos, vel);
    }

    /// MAV_CMD_EXTERNAL_POSITION_ESTIMATE (COMMAND_INT, MAV_FRAME_GLOBAL): a one-shot
    /// reset of a dead-reckoning estimate, as ArduPilot's EKF3 takes it (it refuses
    /// while a position source is being fused): in source set 2 without a fresh
    /// ExternalNav estimate, ACCEPTED, the latitude and longitude become the
    /// estimator's horizontal position (through [`World::set_external_nav`](crate::world::World::set_external_nav) at the
    /// current time, keeping its height and velocity: the world navigates on it from
    /// the next tick, and reports ExternalNav aiding for up to
    /// [`EXTNAV_FRESH_S`] after it); on GNSS (source set 1) or while a fresh
    /// ExternalNav estimate is being fused, MAV_RESULT_FAILED. A frame other than
    /// MAV_FRAME_GLOBAL (altitude unused) or an invalid latitude/longitude: DENIED.
    pub(super) fn external_position_estimate(
        &mut self,
        c: &dialect::COMMAND_INT_DATA,
    ) -> dialect::MavResult {
        use dialect::MavResult as R;
        let lat_deg = f64::from(c.x) * 1e-7;
        let lon_deg = f64::from(c.y) * 1e-7;
        if c.frame != dialect::MavFrame::MAV_FRAME_GLOBAL
            || !(-90.0..=90.0).contains(&lat_deg)
            || !(-180.0..=180.0).contains(&lon_deg)
        {
            return R::MAV_RESULT_DENIED;
        }
        let est = self.world.observation().estimator;
        if est.source != Source::Inertial || est.aiding == Aiding::ExternalNav {
            return R::MAV_RESULT_FAILED;
        }
        let home_alt_m = self.world.frame().home.alt_m;
        let mut enu = self
            .world
            .frame()
            .geodetic_to_enu(&Geodetic::from_deg(lat_deg, lon_deg, home_alt_m));
        enu.z = est.pos_enu_m.z;
        self.fuse_extnav(enu, est.vel_enu_m_s);
        R::MAV_RESULT_ACCEPTED
    }

    /// A STATUSTEXT when the estimator's aiding changes, in ArduPilot EKF3's words
    /// (`AP_NavEKF3_Control.cpp`): "EKF3 IMU0 is using GPS", "EKF3 IMU0 is using
    /// external nav data", and "EKF3 IMU0 stopped aiding" when it dead-reckons (EKF3
    /// says that only once its position timeout passes and it gives up aiding; this
    /// SITL says it as soon as the estimate is older than [`EXTNAV_FRESH_S`]).
    /// As PX4, EKF2's texts and its dead-reckoning timeout instead (`ekf2`).
    pub(super) fn report_aiding(&mut self, out: &mut Vec<MavMessage>) {
        if self.kind == AutopilotKind::Px4 {
            self.report_ekf2(out);
            return;
        }
        let aiding = self.world.observation().estimator.aiding;
        if aiding == self.aiding {
            return;
        }
        self.aiding = aiding;
        use dialect::MavSeverity as S;
        let (severity, text) = match aiding {
            Aiding::Gnss => (S::MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS"),
            Aiding::ExternalNav => (S::MAV_SEVERITY_INFO, "EKF3 IMU0 is using external nav data"),
            Aiding::DeadReckoning => (S::MAV_SEVERITY_WARNING, "EKF3 IMU0 stopped aiding"),
        };
        out.push(messages::statustext(severity, text));
    }

    /// MAV_CMD_SET_EKF_SOURCE_SET: param1 1 is GNSS, 2 the inertial source
    /// (ExternalNav while fresh); any other value is DENIED.
    pub(super) fn set_source_set(
        &mut self,
        p: [f32; 7],
        after: &mut Vec<MavMessage>,
    ) -> dialect::MavResult {
        use dialect::MavResult as R;
        match p[0] {
            1.0 => {
                self.switch_source(Source::Gnss, after);
                R::MAV_RESULT_ACCEPTED
            }
            2.0 => {
                self.switch_source(Source::Inertial, after);
                R::MAV_RESULT_ACCEPTED
            }
            _ => R::MAV_RESULT_DENIED,
        }
    }

    /// Switch the world to `source`; a STATUSTEXT names the new source set
    /// (nothing when it is already in use).
    fn switch_source(&mut self, source: Source, after: &mut Vec<MavMessage>) {
        if self.world.source() != source {
            self.world.set_source(source);
            let text = match source {
                Source::Gnss => "SITL: EKF source set 1 (gnss)",
                Source::Inertial => "SITL: EKF source set 2 (inertial)",
            };
            after.push(messages::statustext(
                dialect::MavSeverity::MAV_SEVERITY_NOTICE,
                text,
            ));
        }
    }
}
