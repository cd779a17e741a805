//! PX4's EKF2 as the SITL plays it (`serve --autopilot px4`): the parameter table
//! ([`Params::px4_extnav`]) and the rules by which the estimator stand-in fuses
//! GNSS and the companion's external vision, as PX4's EKF2 documentation states
//! them (docs.px4.io, "Using the ECL EKF" and "Using Vision or Motion Capture
//! Systems"; parameter definitions in PX4-Autopilot `src/modules/ekf2/module.yaml`,
//! `params_gnss.yaml`, `params_external_vision.yaml`):
//!
//! - **GNSS** is fused while EKF2_GPS_CTRL's bit 0 (longitude/latitude) is set: the
//!   world's source is GNSS; with it cleared the source is inertial (external
//!   vision while fresh, else dead reckoning). A PARAM_SET takes effect at once;
//!   PX4 has no EKF source sets (MAV_CMD_SET_EKF_SOURCE_SET is UNSUPPORTED).
//! - **External vision** (ODOMETRY, pose in MAV_FRAME_LOCAL_NED or
//!   MAV_FRAME_LOCAL_FRD, velocity in the local frame or MAV_FRAME_BODY_FRD; or
//!   VISION_POSITION_ESTIMATE) is fused only with EKF2_EV_CTRL's bit 0 (horizontal
//!   position) set — the world navigates on the estimate's position, so velocity-only
//!   fusion (bit 2 alone) counts as not configured — and only while it arrives at
//!   [`EV_MIN_RATE_HZ`] or more, averaged over the last [`EV_RATE_WINDOW_S`] of world
//!   time (receipts counted whatever the parameters say). PX4 asks for 30–50 Hz;
//!   below 20 Hz EKF2's delayed-time buffer runs without a sample on most fusion
//!   steps, so the SITL refuses to fuse (counted in `Counters::extnav_slow`) and
//!   the world dead-reckons once the last fused estimate is older than
//!   [`crate::world::EXTNAV_FRESH_S`]. The first estimates of a stream are not fused
//!   until the window holds enough of them (0.7 s at 30 Hz).
//! - **Dead reckoning** on the IMU when nothing aids it, until EKF2_NOAID_TOUT (µs,
//!   default 5 s) after the last aiding; then the horizontal position is declared
//!   invalid: ESTIMATOR_STATUS drops its horizontal position and velocity flags and
//!   GLOBAL_POSITION_INT stops until an aiding source is fused again (PX4's
//!   `EKF2::PublishGlobalPosition` publishes only while `global_position_is_valid()`).
//!
//! The table starts as a vehicle correctly configured for driftguard's `extnav`
//! fallback: PX4's defaults but EKF2_EV_CTRL = 5 (horizontal position + 3-D
//! velocity; PX4's default 0 fuses no external vision) and EKF2_HGT_REF = 0
//! (barometer; PX4's default 1, GNSS, leaves the height without its reference once
//! GNSS fusion is turned off). MAV_ODOM_LP is not in the table: PX4 v1.14 removed it.
//! COM_POS_FS_DELAY (commander, INT32 s, default 1) is reported only: the SITL has no
//! position-loss failsafe.

use super::messages::{self, MavMessage};
use super::params::{ParamEncoding, ParamType, Params};
use super::{Autopilot, AutopilotKind};
use crate::world::{Aiding, Source};
use mavlink::dialects::all as dialect;
use std::collections::VecDeque;

/// The lowest external-vision rate fused, Hz (averaged over [`EV_RATE_WINDOW_S`]).
pub const EV_MIN_RATE_HZ: f64 = 20.0;
/// The window the external-vision rate is averaged over, s of world time.
pub const EV_RATE_WINDOW_S: f64 = 1.0;
/// At most this many receipt times are kept (a bound on memory at any rate).
const EV_RATE_CAP: usize = 1024;

/// PX4's EKF2 and external-vision parameters (name order, as PX4 numbers them),
/// set for the `extnav` fallback (module documentation). PX4 stores booleans,
/// enums and bitmasks as INT32.
const PX4_DEFAULTS: [(&str, ParamType, f32); 13] = {
    use ParamType::{Int32 as I, Real32 as F};
    [
        ("COM_POS_FS_DELAY", I, 1.0),
        ("EKF2_EN", I, 1.0),
        ("EKF2_EVP_NOISE", F, 0.1),
        ("EKF2_EVV_NOISE", F, 0.1),
        ("EKF2_EV_CTRL", I, 5.0),
        ("EKF2_EV_DELAY", F, 0.0),
        ("EKF2_EV_NOISE_MD", I, 0.0),
        ("EKF2_EV_QMIN", I, 0.0),
        ("EKF2_GPS_CTRL", I, 7.0),
        ("EKF2_HGT_REF", I, 0.0),
        ("EKF2_NOAID_TOUT", I, 5_000_000.0),
        ("EKF2_PREDICT_US", I, 10_000.0),
        ("MAV_SYS_ID", I, 1.0),
    ]
};

impl Params {
    /// PX4's EKF2 / external-vision parameters, set for the `extnav` fallback
    /// (module documentation), with MAV_SYS_ID = `system_id`, sent bytewise.
    pub fn px4_extnav(system_id: u8) -> Params {
        let mut p = Params::from_table(&PX4_DEFAULTS, ParamEncoding::Bytewise);
        p.set("MAV_SYS_ID", f32::from(system_id));
        p
    }
}

/// EKF2's bookkeeping beyond the world: when external vision arrived, and how
/// long the estimate has gone without aiding.
#[derive(Debug, Clone, Default)]
pub(super) struct Ekf2State {
    /// World times of the external-vision estimates received in the last window.
    ev_receipts: VecDeque<f64>,
    /// The world time of the last tick with GNSS or external-vision aiding, s.
    last_aided_t_s: f64,
    /// The horizontal position declared invalid (dead reckoning beyond
    /// EKF2_NOAID_TOUT).
    position_invalid: bool,
}

impl Ekf2State {
    /// Note an estimate received at `t_s`; its rate over the window now, Hz.
    fn note_ev(&mut self, t_s: f64) -> f64 {
        self.ev_receipts.push_back(t_s);
        while self.ev_receipts.front().is_some_and(|&t| {
            t <= t_s - EV_RATE_WINDOW_S + 1e-9 || self.ev_receipts.len() > EV_RATE_CAP
        }) {
            self.ev_receipts.pop_front();
        }
        self.ev_receipts.len() as f64 / EV_RATE_WINDOW_S
    }
}

impl Autopilot {
    /// Make the estimator obey the parameters as they are now. As PX4: GNSS is the
    /// source while EKF2_GPS_CTRL's bit 0 is set, inertial otherwise. ArduPilot's
    /// source set changes only by MAV_CMD_SET_EKF_SOURCE_SET: nothing to do.
    pub(super) fn apply_params(&mut self) {
        if self.kind != AutopilotKind::Px4 {
            return;
        }
        let source = if self.param_bit("EKF2_GPS_CTRL", 0) {
            Source::Gnss
        } else {
            Source::Inertial
        };
        if self.world.source() != source {
            self.world.set_source(source);
        }
    }

    /// Is bit `bit` of integer parameter `name` set?
    fn param_bit(&self, name: &str, bit: u32) -> bool {
        self.params
            .get(name)
            .is_some_and(|v| (v as i64) & (1 << bit) != 0)
    }

    /// As PX4: may an external-vision estimate received now be fused? Counts the
    /// receipt toward the rate; a slow stream is counted in `extnav_slow`.
    pub(super) fn ev_rate_ok(&mut self) -> bool {
        let rate_hz = self.ekf2.note_ev(self.world.observation().t_s);
        let ok = rate_hz >= EV_MIN_RATE_HZ;
        if !ok {
            self.counters.extnav_slow += 1;
        }
        ok
    }

    /// As PX4: EKF2_EV_CTRL fuses the horizontal position (bit 0).
    pub(super) fn ev_configured(&self) -> bool {
        self.param_bit("EKF2_EV_CTRL", 0)
    }

    /// As PX4: is the horizontal position valid (aided, or dead-reckoning for at
    /// most EKF2_NOAID_TOUT)? Always true as ArduPilot.
    pub fn position_valid(&self) -> bool {
        !(self.kind == AutopilotKind::Px4 && self.ekf2.position_invalid)
    }

    /// As PX4, after each tick: track the last aided time, declare the horizontal
    /// position invalid beyond EKF2_NOAID_TOUT and valid again when aided, with a
    /// STATUSTEXT on each change; and a STATUSTEXT on each change of aiding.
    pub(super) fn report_ekf2(&mut self, out: &mut Vec<MavMessage>) {
        use dialect::MavSeverity as S;
        let obs = self.world.observation();
        let (t_s, aiding) = (obs.t_s, obs.estimator.aiding);
        if aiding != Aiding::DeadReckoning {
            self.ekf2.last_aided_t_s = t_s;
        }
        let timeout_s = f64::from(self.params.get("EKF2_NOAID_TOUT").unwrap_or(5e6)) * 1e-6;
        let invalid = aiding == Aiding::DeadReckoning && t_s - self.ekf2.last_aided_t_s > timeout_s;
        if aiding != self.aiding {
            self.aiding = aiding;
            let (severity, text) = match aiding {
                Aiding::Gnss => (S::MAV_SEVERITY_INFO, "SITL: EKF2 fusing GNSS"),
                Aiding::ExternalNav => (S::MAV_SEVERITY_INFO, "SITL: EKF2 fusing external vision"),
                Aiding::DeadReckoning => (S::MAV_SEVERITY_WARNING, "SITL: EKF2 dead reckoning"),
            };
            out.push(messages::statustext(severity, text));
        }
        if invalid != self.ekf2.position_invalid {
            self.ekf2.position_invalid = invalid;
            let (severity, text) = if invalid {
                (
                    S::MAV_SEVERITY_CRITICAL,
                    "SITL: EKF2 no aiding: position invalid",
                )
            } else {
                (S::MAV_SEVERITY_INFO, "SITL: EKF2 position valid again")
            };
            out.push(messages::statustext(severity, text));
        }
    }

    /// Seconds since the estimate was last aided (0 while aided).
    pub(super) fn unaided_s(&self) -> f64 {
        (self.world.observation().t_s - self.ekf2.last_aided_t_s).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_px4_table_is_in_name_order_with_px4s_types() {
        let p = Params::px4_extnav(3);
        let names: Vec<&str> = p.iter().map(|q| q.name).collect();
        let mut sorted = names.clone();
        sorted.sort_unstable();
        assert_eq!(names, sorted);
        assert!(p.iter().all(|q| q.name.len() <= 16));
        assert!(
            p.iter()
                .all(|q| matches!(q.ty, ParamType::Int32 | ParamType::Real32))
        );
        assert_eq!(p.get("MAV_SYS_ID"), Some(3.0));
        assert_eq!(p.get("EKF2_GPS_CTRL"), Some(7.0));
        assert_eq!(p.get("EKF2_NOAID_TOUT"), Some(5e6));
        assert_eq!(p.encoding(), ParamEncoding::Bytewise);
    }

    #[test]
    fn the_ev_rate_is_counted_over_the_window() {
        let mut s = Ekf2State::default();
        // 30 Hz in lockstep: six receipts per 0.2 s tick, all at the tick's time.
        let mut rate = 0.0;
        for k in 0..10 {
            for _ in 0..6 {
                rate = s.note_ev(f64::from(k) * 0.2);
            }
        }
        assert_eq!(rate, 30.0);
        let mut s = Ekf2State::default();
        for k in 0..50 {
            rate = s.note_ev(f64::from(k) * 0.2);
        }
        assert_eq!(rate, 5.0);
    }
}
