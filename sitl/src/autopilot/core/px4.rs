//! The per-autopilot policy: what the SITL says and obeys as ArduCopter
//! ([`AutopilotKind::ArduPilot`], the default) or as PX4
//! ([`AutopilotKind::Px4`], `serve --autopilot px4`). The vehicle dynamics, the
//! world, the streams and the estimator are the same; the kind decides the
//! HEARTBEAT, the custom-mode numbers, DO_SET_MODE's parameters, the parameter
//! table and its encoding, the streams sent unasked, and when the estimator fuses
//! GNSS and the companion's external navigation.
//!
//! PX4's custom mode (`src/modules/commander/px4_custom_mode.h`, union
//! `px4_custom_mode`: a reserved u16, then `main_mode`, then `sub_mode`):
//! custom_mode = main_mode << 16 | sub_mode << 24, main modes MANUAL 1, ALTCTL 2,
//! POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7; AUTO's sub modes READY 1,
//! TAKEOFF 2, LOITER 3, MISSION 4, RTL 5, LAND 6. The SITL's behaviours map onto
//! them one to one: GUIDED's velocity setpoints are OFFBOARD, AUTO (the flow field
//! to the goal) is AUTO.MISSION, LOITER is AUTO.LOITER (MAVSDK's HOLD), RTL is
//! AUTO.RTL, LAND is AUTO.LAND, and BRAKE (stop and hold) is POSCTL with the sticks
//! centred (the SITL has no RC: POSCTL holds). base_mode as PX4's commander sets it
//! per navigation state (`state_machine_helper.cpp`, `get_mavlink_mode_state`):
//! CUSTOM_MODE_ENABLED always, SAFETY_ARMED when armed, AUTO + STABILIZE + GUIDED in
//! the AUTO modes and OFFBOARD, MANUAL_INPUT + STABILIZE + GUIDED in POSCTL.
//!
//! MAV_CMD_DO_SET_MODE as PX4's commander reads it (`Commander::handle_command`):
//! param1 the base mode (CUSTOM_MODE_ENABLED must be set), param2 the main mode,
//! param3 the sub mode; a mode the SITL flies is ACCEPTED, a PX4 mode it does not
//! fly (MANUAL, ALTCTL, ACRO, STABILIZED, AUTO.READY, AUTO.TAKEOFF, unknown numbers)
//! TEMPORARILY_REJECTED, as PX4 answers a denied transition.

use super::Mode;
use mavlink::dialects::all as dialect;

/// Which autopilot the SITL presents itself as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AutopilotKind {
    /// ArduCopter 4.5 (the default; driftguard's own runs).
    #[default]
    ArduPilot,
    /// PX4 (multicopter, EKF2).
    Px4,
}

impl AutopilotKind {
    /// Lower-case name as the CLI spells it (`ardupilot`, `px4`).
    pub fn name(self) -> &'static str {
        match self {
            AutopilotKind::ArduPilot => "ardupilot",
            AutopilotKind::Px4 => "px4",
        }
    }

    /// The kind called `s` (as [`AutopilotKind::name`] spells it).
    pub fn from_name(s: &str) -> Option<AutopilotKind> {
        [AutopilotKind::ArduPilot, AutopilotKind::Px4]
            .into_iter()
            .find(|k| k.name() == s)
    }

    /// HEARTBEAT.custom_mode of `mode`.
    pub fn custom_mode(self, mode: Mode) -> u32 {
        match self {
            AutopilotKind::ArduPilot => mode.custom_mode(),
            AutopilotKind::Px4 => {
                let (main, sub) = px4_mode(mode);
                px4_custom_mode(main, sub)
            }
        }
    }

    /// The mode's name as the autopilot's ground stations print it (ArduPilot
    /// `GUIDED`; PX4 `OFFBOARD`, `AUTO.LOITER`, …).
    pub fn mode_name(self, mode: Mode) -> &'static str {
        match self {
            AutopilotKind::ArduPilot => mode.name(),
            AutopilotKind::Px4 => match mode {
                Mode::Guided => "OFFBOARD",
                Mode::Auto => "AUTO.MISSION",
                Mode::Loiter => "AUTO.LOITER",
                Mode::Rtl => "AUTO.RTL",
                Mode::Land => "AUTO.LAND",
                Mode::Brake => "POSCTL",
            },
        }
    }

    /// HEARTBEAT.autopilot.
    pub fn mav_autopilot(self) -> dialect::MavAutopilot {
        match self {
            AutopilotKind::ArduPilot => dialect::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            AutopilotKind::Px4 => dialect::MavAutopilot::MAV_AUTOPILOT_PX4,
        }
    }

    /// HEARTBEAT.base_mode in `mode`, armed or not (see the module documentation).
    pub fn base_mode(self, mode: Mode, armed: bool) -> dialect::MavModeFlag {
        use dialect::MavModeFlag as F;
        let mut base = match self {
            AutopilotKind::ArduPilot => {
                F::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | F::MAV_MODE_FLAG_STABILIZE_ENABLED
                    | F::MAV_MODE_FLAG_GUIDED_ENABLED
            }
            AutopilotKind::Px4 if mode == Mode::Brake => {
                F::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | F::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                    | F::MAV_MODE_FLAG_STABILIZE_ENABLED
                    | F::MAV_MODE_FLAG_GUIDED_ENABLED
            }
            AutopilotKind::Px4 => {
                F::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | F::MAV_MODE_FLAG_AUTO_ENABLED
                    | F::MAV_MODE_FLAG_STABILIZE_ENABLED
                    | F::MAV_MODE_FLAG_GUIDED_ENABLED
            }
        };
        if armed {
            base |= F::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        base
    }
}

/// PX4 main modes (`PX4_CUSTOM_MAIN_MODE`, `px4_custom_mode.h`).
pub mod main_mode {
    /// MANUAL.
    pub const MANUAL: u8 = 1;
    /// ALTCTL.
    pub const ALTCTL: u8 = 2;
    /// POSCTL.
    pub const POSCTL: u8 = 3;
    /// AUTO (with a sub mode).
    pub const AUTO: u8 = 4;
    /// ACRO.
    pub const ACRO: u8 = 5;
    /// OFFBOARD.
    pub const OFFBOARD: u8 = 6;
    /// STABILIZED.
    pub const STABILIZED: u8 = 7;
}

/// PX4 AUTO sub modes (`PX4_CUSTOM_SUB_MODE_AUTO`, `px4_custom_mode.h`).
pub mod auto_sub_mode {
    /// AUTO.READY.
    pub const READY: u8 = 1;
    /// AUTO.TAKEOFF.
    pub const TAKEOFF: u8 = 2;
    /// AUTO.LOITER (MAVSDK's HOLD).
    pub const LOITER: u8 = 3;
    /// AUTO.MISSION.
    pub const MISSION: u8 = 4;
    /// AUTO.RTL.
    pub const RTL: u8 = 5;
    /// AUTO.LAND.
    pub const LAND: u8 = 6;
}

/// PX4's custom_mode of (main mode, sub mode): main << 16 | sub << 24.
pub const fn px4_custom_mode(main: u8, sub: u8) -> u32 {
    (main as u32) << 16 | (sub as u32) << 24
}

/// The PX4 (main mode, sub mode) the SITL reports for `mode`.
pub fn px4_mode(mode: Mode) -> (u8, u8) {
    use auto_sub_mode as S;
    use main_mode as M;
    match mode {
        Mode::Guided => (M::OFFBOARD, 0),
        Mode::Auto => (M::AUTO, S::MISSION),
        Mode::Loiter => (M::AUTO, S::LOITER),
        Mode::Rtl => (M::AUTO, S::RTL),
        Mode::Land => (M::AUTO, S::LAND),
        Mode::Brake => (M::POSCTL, 0),
    }
}

/// The SITL mode PX4's (main, sub) selects, if the SITL flies it. POSCTL's sub
/// mode is ignored (PX4 takes any as POSCTL) and so is OFFBOARD's.
pub fn mode_from_px4(main: u8, sub: u8) -> Option<Mode> {
    use main_mode as M;
    match main {
        M::OFFBOARD => Some(Mode::Guided),
        M::POSCTL => Some(Mode::Brake),
        M::AUTO => Mode::ALL
            .into_iter()
            .find(|&m| px4_mode(m) == (M::AUTO, sub)),
        _ => None,
    }
}

/// The SITL mode of a PX4 HEARTBEAT-style custom_mode (the legacy SET_MODE).
pub fn mode_from_px4_custom(custom_mode: u32) -> Option<Mode> {
    let [_, _, main, sub] = custom_mode.to_le_bytes();
    mode_from_px4(main, sub)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The numbers of `px4_custom_mode.h` (PX4-Autopilot,
    /// src/modules/commander/px4_custom_mode.h: `PX4_CUSTOM_MAIN_MODE_MANUAL = 1`,
    /// then ALTCTL, POSCTL, AUTO, ACRO, OFFBOARD, STABILIZED in order;
    /// `PX4_CUSTOM_SUB_MODE_AUTO_READY = 1`, then TAKEOFF, LOITER, MISSION, RTL,
    /// LAND) and the union's layout (u16 reserved, u8 main_mode, u8 sub_mode, read
    /// as a little-endian u32).
    #[test]
    fn px4_custom_modes_are_px4s_published_numbers() {
        use auto_sub_mode as S;
        use main_mode as M;
        let main = [
            M::MANUAL,
            M::ALTCTL,
            M::POSCTL,
            M::AUTO,
            M::ACRO,
            M::OFFBOARD,
            M::STABILIZED,
        ];
        assert_eq!(main, [1, 2, 3, 4, 5, 6, 7]);
        let sub = [S::READY, S::TAKEOFF, S::LOITER, S::MISSION, S::RTL, S::LAND];
        assert_eq!(sub, [1, 2, 3, 4, 5, 6]);
        // The union: bytes [reserved, reserved, main_mode, sub_mode].
        assert_eq!(px4_custom_mode(4, 3), u32::from_le_bytes([0, 0, 4, 3]));
        let px4 = AutopilotKind::Px4;
        assert_eq!(px4.custom_mode(Mode::Guided), 393_216); // OFFBOARD 6 << 16
        assert_eq!(px4.custom_mode(Mode::Brake), 196_608); // POSCTL 3 << 16
        assert_eq!(px4.custom_mode(Mode::Loiter), 50_593_792); // AUTO.LOITER
        assert_eq!(px4.custom_mode(Mode::Auto), 67_371_008); // AUTO.MISSION
        assert_eq!(px4.custom_mode(Mode::Rtl), 84_148_224); // AUTO.RTL
        assert_eq!(px4.custom_mode(Mode::Land), 100_925_440); // AUTO.LAND
        for m in Mode::ALL {
            assert_eq!(mode_from_px4_custom(px4.custom_mode(m)), Some(m));
        }
        for (main, sub) in [
            (1, 0),
            (2, 0),
            (5, 0),
            (7, 0),
            (4, 1),
            (4, 2),
            (4, 9),
            (9, 0),
        ] {
            assert_eq!(mode_from_px4(main, sub), None, "{main}.{sub}");
        }
    }

    #[test]
    fn ardupilot_keeps_its_numbers_and_names() {
        let ap = AutopilotKind::ArduPilot;
        for m in Mode::ALL {
            assert_eq!(ap.custom_mode(m), m.custom_mode());
            assert_eq!(ap.mode_name(m), m.name());
        }
        assert_eq!(AutopilotKind::from_name("px4"), Some(AutopilotKind::Px4));
        assert_eq!(AutopilotKind::from_name("PX4"), None);
        assert_eq!(AutopilotKind::default(), AutopilotKind::ArduPilot);
    }
}
