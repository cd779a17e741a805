//! Flight modes and arming: what velocity the vehicle flies each tick.
//!
//! [`Mode`] numbers as ArduCopter's; DO_SET_MODE (and the legacy SET_MODE)
//! enter a mode, and entering a different mode drops the GUIDED setpoint,
//! the takeoff and the landing point. GUIDED flies the last velocity
//! setpoint for [`GUIDED_TIMEOUT_S`] of world time, or climbs to a
//! NAV_TAKEOFF height; AUTO flies the flow field at (1, 1, 0); RTL flies
//! home, then lands; LAND descends and disarms on the ground. Climbs and
//! descents are flown as tight spirals over their point (the flight-path
//! angle limit of the world's kinematics). Disarming in flight is refused
//! unless forced ([`FORCE_DISARM_MAGIC`]). All navigation uses the
//! estimator's position, so a spoofed fix misleads these modes too.

use super::commands::id_param;
use super::px4;
use super::{
    Autopilot, FORCE_DISARM_MAGIC, GUIDED_TIMEOUT_S, LAND_SPEED_M_S, LANDED_HEIGHT_M,
    ORBIT_RADIUS_M, RTL_ARRIVED_M,
};
use crate::flow::FlowParams;
use crate::world::Command;
use mavlink::dialects::all as dialect;
use nalgebra::Vector3;

/// ArduCopter flight modes the SITL flies, with their `custom_mode` numbers
/// (ArduPilot `ArduCopter/mode.h`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Mode {
    /// 3: fly to the goal with the flow field at (1, 1, 0).
    Auto,
    /// 4: velocity setpoints from the companion.
    Guided,
    /// 5: hold.
    Loiter,
    /// 6: return to home, then land.
    Rtl,
    /// 9: descend and disarm.
    Land,
    /// 17: stop and hold.
    Brake,
}

impl Mode {
    /// Every mode.
    pub const ALL: [Mode; 6] = [
        Mode::Auto,
        Mode::Guided,
        Mode::Loiter,
        Mode::Rtl,
        Mode::Land,
        Mode::Brake,
    ];

    /// ArduCopter `custom_mode` number.
    pub fn custom_mode(self) -> u32 {
        match self {
            Mode::Auto => 3,
            Mode::Guided => 4,
            Mode::Loiter => 5,
            Mode::Rtl => 6,
            Mode::Land => 9,
            Mode::Brake => 17,
        }
    }

    /// The mode with ArduCopter number `n`, if the SITL flies it.
    pub fn from_custom_mode(n: u32) -> Option<Mode> {
        Mode::ALL.into_iter().find(|m| m.custom_mode() == n)
    }

    /// Upper-case name as ArduPilot prints it.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Auto => "AUTO",
            Mode::Guided => "GUIDED",
            Mode::Loiter => "LOITER",
            Mode::Rtl => "RTL",
            Mode::Land => "LAND",
            Mode::Brake => "BRAKE",
        }
    }
}

impl Autopilot {
    /// MAV_CMD_DO_SET_MODE: param1 must carry MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    /// param2 a mode number of [`Mode`]; otherwise DENIED.
    pub(super) fn set_mode(&mut self, p: [f32; 7]) -> dialect::MavResult {
        use dialect::MavResult as R;
        // param1: base mode with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED; param2: mode.
        let custom_enabled = p[0].is_finite() && (p[0] as u32) & 1 != 0;
        let Some(mode) = id_param(p[1]).and_then(Mode::from_custom_mode) else {
            return R::MAV_RESULT_DENIED;
        };
        if !custom_enabled {
            return R::MAV_RESULT_DENIED;
        }
        self.enter(mode);
        R::MAV_RESULT_ACCEPTED
    }

    /// MAV_CMD_DO_SET_MODE as PX4 reads it: param1 the base mode (with
    /// MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, else DENIED), param2 the main mode, param3
    /// the sub mode; a mode the SITL flies is ACCEPTED, any other
    /// TEMPORARILY_REJECTED (PX4's answer to a denied transition; see [`px4`]).
    pub(super) fn set_mode_px4(&mut self, p: [f32; 7]) -> dialect::MavResult {
        use dialect::MavResult as R;
        let custom_enabled = p[0].is_finite() && (p[0] as u32) & 1 != 0;
        if !custom_enabled {
            return R::MAV_RESULT_DENIED;
        }
        let byte = |x: f32| id_param(x).and_then(|n| u8::try_from(n).ok());
        let Some(mode) = byte(p[1])
            .zip(byte(p[2]).or(Some(0)))
            .and_then(|(main, sub)| px4::mode_from_px4(main, sub))
        else {
            return R::MAV_RESULT_TEMPORARILY_REJECTED;
        };
        self.enter(mode);
        R::MAV_RESULT_ACCEPTED
    }

    /// Enter `mode`; a different mode drops the setpoint, the takeoff and the
    /// landing point.
    pub(super) fn enter(&mut self, mode: Mode) {
        if mode != self.mode {
            self.mode = mode;
            self.setpoint = None;
            self.takeoff = None;
            self.land_over = None;
        }
    }

    /// SET_POSITION_TARGET_LOCAL_NED: a velocity setpoint (NED → ENU) obeyed in
    /// GUIDED, in a local NED frame, with all three velocities given and
    /// finite; anything else is counted as ignored. It ends a takeoff.
    pub(super) fn setpoint(&mut self, s: &dialect::SET_POSITION_TARGET_LOCAL_NED_DATA) {
        use dialect::PositionTargetTypemask as T;
        self.counters.setpoints += 1;
        let frame_ok = matches!(
            s.coordinate_frame,
            dialect::MavFrame::MAV_FRAME_LOCAL_NED | dialect::MavFrame::MAV_FRAME_LOCAL_OFFSET_NED
        );
        let vel_ignored = s.type_mask.intersects(
            T::POSITION_TARGET_TYPEMASK_VX_IGNORE
                | T::POSITION_TARGET_TYPEMASK_VY_IGNORE
                | T::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
        );
        let finite = s.vx.is_finite() && s.vy.is_finite() && s.vz.is_finite();
        if self.mode != Mode::Guided || !frame_ok || vel_ignored || !finite {
            self.counters.setpoints_ignored += 1;
            return;
        }
        // NED → ENU: east = vy, north = vx, up = −vz.
        let v = Vector3::new(f64::from(s.vy), f64::from(s.vx), -f64::from(s.vz));
        self.setpoint = Some((v, self.world.observation().t_s));
        self.takeoff = None;
    }

    /// MAV_CMD_COMPONENT_ARM_DISARM: param1 1 arms; 0 disarms on the ground
    /// or with [`FORCE_DISARM_MAGIC`] in param2, and FAILS in flight.
    pub(super) fn arm_disarm(&mut self, p: [f32; 7]) -> dialect::MavResult {
        use dialect::MavResult as R;
        if p[0] == 1.0 {
            self.armed = true;
            R::MAV_RESULT_ACCEPTED
        } else if p[0] == 0.0 {
            if self.height_m() <= LANDED_HEIGHT_M || p[1] == FORCE_DISARM_MAGIC {
                self.armed = false;
                R::MAV_RESULT_ACCEPTED
            } else {
                R::MAV_RESULT_FAILED // ArduCopter refuses to disarm in flight
            }
        } else {
            R::MAV_RESULT_DENIED
        }
    }

    /// MAV_CMD_NAV_TAKEOFF (param7: height above home, m, within the arena):
    /// armed and in GUIDED only, climbing over the current position.
    pub(super) fn takeoff(&mut self, p: [f32; 7]) -> dialect::MavResult {
        use dialect::MavResult as R;
        let alt = f64::from(p[6]);
        if !self.armed || self.mode != Mode::Guided {
            return R::MAV_RESULT_FAILED;
        }
        if !alt.is_finite() || alt <= 0.0 || alt > self.world.scenario().arena.max_enu_m.z {
            return R::MAV_RESULT_DENIED;
        }
        let nav = self.world.observation().nav_pos_enu_m();
        self.takeoff = Some((alt, [nav.x, nav.y]));
        self.setpoint = None;
        R::MAV_RESULT_ACCEPTED
    }

    /// EXTENDED_SYS_STATE's landed state, as ArduCopter's `landed_state()`: on
    /// the ground at or below [`LANDED_HEIGHT_M`] above home (or disarmed there),
    /// landing in LAND (RTL's final descent is LAND), taking off while a
    /// NAV_TAKEOFF climb is under way, else in the air.
    pub(super) fn landed_state(&self) -> dialect::MavLandedState {
        use dialect::MavLandedState as L;
        if self.height_m() <= LANDED_HEIGHT_M {
            L::MAV_LANDED_STATE_ON_GROUND
        } else if self.mode == Mode::Land {
            L::MAV_LANDED_STATE_LANDING
        } else if self.takeoff.is_some() {
            L::MAV_LANDED_STATE_TAKEOFF
        } else {
            L::MAV_LANDED_STATE_IN_AIR
        }
    }

    /// Height above home as the estimator believes it, m.
    fn height_m(&self) -> f64 {
        self.world.observation().nav_pos_enu_m().z
    }

    /// The velocity the current mode commands this tick, ENU m/s (or the
    /// flow field in AUTO).
    pub(super) fn mode_command(&mut self) -> Command {
        let hold = Command::Velocity(Vector3::zeros());
        if self.world.outcome().is_some() || !self.armed {
            return hold;
        }
        let obs = self.world.observation();
        let nav = obs.nav_pos_enu_m();
        let t_s = obs.t_s;
        let sc = self.world.scenario();
        match self.mode {
            Mode::Guided => {
                if let Some((alt, over)) = self.takeoff {
                    if nav.z >= alt {
                        self.takeoff = None;
                        return hold;
                    }
                    let climb = sc.limits.climb_rate_m_s.min((alt - nav.z) / sc.dt_s);
                    return self.vertical_over(over, climb);
                }
                match self.setpoint {
                    Some((v, t0)) if t_s - t0 <= GUIDED_TIMEOUT_S => Command::Velocity(v),
                    _ => {
                        self.setpoint = None;
                        hold
                    }
                }
            }
            Mode::Auto => Command::Flow(FlowParams::nominal()),
            Mode::Loiter | Mode::Brake => hold,
            Mode::Rtl => {
                let to_home = Vector3::new(-nav.x, -nav.y, 0.0);
                let d = to_home.norm();
                if d <= RTL_ARRIVED_M {
                    self.mode = Mode::Land;
                    self.land_over = Some([0.0, 0.0]);
                    return self.land_command();
                }
                let speed = sc.cruise_speed_m_s.min(d / sc.dt_s);
                Command::Velocity(to_home * (speed / d))
            }
            Mode::Land => self.land_command(),
        }
    }

    /// Descend over the landing point (set at the descent's start) and
    /// disarm once landed.
    fn land_command(&mut self) -> Command {
        let nav = self.world.observation().nav_pos_enu_m();
        if nav.z <= LANDED_HEIGHT_M {
            self.armed = false; // ArduCopter disarms after landing
            return Command::Velocity(Vector3::zeros());
        }
        let over = *self.land_over.get_or_insert([nav.x, nav.y]);
        let v = LAND_SPEED_M_S.min(nav.z / self.world.dt_s());
        self.vertical_over(over, -v)
    }

    /// Climb (`v_up_m_s` > 0) or descend over the ENU point `over`. The
    /// world's kinematics limit the flight-path angle (the paper's
    /// constraint), so a vertical command is flown with the least horizontal
    /// speed that angle allows, steered back toward `over`: a tight spiral
    /// (radius ≈ speed / yaw rate, a few metres) instead of a glide away.
    fn vertical_over(&self, over: [f64; 2], v_up_m_s: f64) -> Command {
        let obs = self.world.observation();
        let nav = obs.nav_pos_enu_m();
        let lim = &self.world.scenario().limits;
        let tan = lim.flight_path_angle_deg.to_radians().tan();
        let h_speed = if tan > 1e3 {
            0.0
        } else {
            (1.01 * v_up_m_s.abs() / tan.max(1e-3)).min(lim.speed_m_s)
        };
        let to = Vector3::new(over[0] - nav.x, over[1] - nav.y, 0.0);
        let vel = obs.estimator.vel_enu_m_s;
        let dir = if to.norm() > ORBIT_RADIUS_M {
            to / to.norm()
        } else if vel.x.hypot(vel.y) > 1e-6 {
            Vector3::new(vel.x, vel.y, 0.0) / vel.x.hypot(vel.y)
        } else {
            Vector3::new(1.0, 0.0, 0.0)
        };
        Command::Velocity(dir * h_speed + Vector3::new(0.0, 0.0, v_up_m_s))
    }
}
