//! PX4's side of the vocabulary: the custom-mode encoding of HEARTBEAT and
//! MAV_CMD_DO_SET_MODE, the PX4 equivalents of the `mode:NAME` steps, the EKF2
//! parameter that takes GNSS out of the estimator, and how a parameter's value travels
//! in PARAM_VALUE / PARAM_SET.
//!
//! # Custom modes
//! PX4's `custom_mode` is the union `px4_custom_mode` of
//! `src/modules/commander/px4_custom_mode.h` (PX4-Autopilot): bits 16–23 hold the main
//! mode, bits 24–31 the sub mode (the low 16 bits are reserved), so
//! `custom_mode = main << 16 | sub << 24`. MAV_CMD_DO_SET_MODE carries the same two
//! numbers apart: param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (1), param2 = main mode,
//! param3 = sub mode. Main modes: MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5,
//! OFFBOARD 6, STABILIZED 7; AUTO's sub modes: READY 1, TAKEOFF 2, LOITER 3 (QGC's
//! "Hold"), MISSION 4, RTL 5, LAND 6. Only AUTO has sub modes; the others send 0.
//!
//! # The `mode:NAME` table
//! A policy names ArduCopter modes ([`CopterMode`]); on a PX4 vehicle each step is sent
//! as its PX4 equivalent ([`Px4Mode::for_copter`]): LAND → AUTO.LAND, RTL → AUTO.RTL,
//! LOITER (alias HOLD) → AUTO.LOITER, POSHOLD (alias POSCTL) → POSCTL, ALT_HOLD (alias
//! ALTCTL) → ALTCTL. STABILIZE, AUTO, GUIDED, BRAKE and SMART_RTL have no equivalent a
//! failsafe could use (PX4's OFFBOARD needs a setpoint stream, a mission flies on the
//! spoofed position, and PX4 has no brake or SmartRTL mode): such a step is refused.
//!
//! # Parameter values on the wire
//! PARAM_VALUE and PARAM_SET carry every value in a float field. ArduPilot casts an
//! integer parameter to float (`7` travels as `7.0`, "C-cast"); PX4 copies the
//! integer's four bytes into the float ("bytewise", the MAVLink parameter protocol's
//! MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE: `7` travels as the float whose bits are
//! 7, a denormal). The decision here ([`ParamEncoding`]): the autopilot's convention
//! decides (PX4: bytewise, everything else: C-cast) for integer types, REAL32 is a
//! float either way; one tolerance on PX4: an integer-typed value whose float is a
//! non-zero whole number below 2²⁴ is taken as C-cast (some MAVLink bridges convert;
//! bytewise that float would be an integer above 1.06 × 10⁹, beyond any parameter the
//! monitor reads). What the monitor sends follows the autopilot's convention.

#[cfg(test)]
use super::SystemStatus;
use super::{CopterMode, Heartbeat, MAV_AUTOPILOT_PX4};

/// PX4 main mode MANUAL.
pub const PX4_MAIN_MANUAL: u8 = 1;
/// PX4 main mode ALTCTL (altitude control).
pub const PX4_MAIN_ALTCTL: u8 = 2;
/// PX4 main mode POSCTL (position control).
pub const PX4_MAIN_POSCTL: u8 = 3;
/// PX4 main mode AUTO (sub modes below).
pub const PX4_MAIN_AUTO: u8 = 4;
/// PX4 main mode ACRO.
pub const PX4_MAIN_ACRO: u8 = 5;
/// PX4 main mode OFFBOARD.
pub const PX4_MAIN_OFFBOARD: u8 = 6;
/// PX4 main mode STABILIZED.
pub const PX4_MAIN_STABILIZED: u8 = 7;
/// AUTO sub mode READY.
pub const PX4_AUTO_READY: u8 = 1;
/// AUTO sub mode TAKEOFF.
pub const PX4_AUTO_TAKEOFF: u8 = 2;
/// AUTO sub mode LOITER (Hold).
pub const PX4_AUTO_LOITER: u8 = 3;
/// AUTO sub mode MISSION.
pub const PX4_AUTO_MISSION: u8 = 4;
/// AUTO sub mode RTL (Return).
pub const PX4_AUTO_RTL: u8 = 5;
/// AUTO sub mode LAND.
pub const PX4_AUTO_LAND: u8 = 6;

/// A PX4 flight mode: main mode and (for AUTO) sub mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Px4Mode {
    /// Main mode (`PX4_MAIN_*`).
    pub main: u8,
    /// Sub mode (`PX4_AUTO_*` for AUTO, 0 otherwise).
    pub sub: u8,
}

impl Px4Mode {
    /// POSCTL.
    pub const POSCTL: Self = Self::main(PX4_MAIN_POSCTL);
    /// ALTCTL.
    pub const ALTCTL: Self = Self::main(PX4_MAIN_ALTCTL);
    /// AUTO.LOITER (Hold).
    pub const AUTO_LOITER: Self = Self::auto(PX4_AUTO_LOITER);
    /// AUTO.RTL (Return).
    pub const AUTO_RTL: Self = Self::auto(PX4_AUTO_RTL);
    /// AUTO.LAND.
    pub const AUTO_LAND: Self = Self::auto(PX4_AUTO_LAND);

    const fn main(main: u8) -> Self {
        Self { main, sub: 0 }
    }

    const fn auto(sub: u8) -> Self {
        Self {
            main: PX4_MAIN_AUTO,
            sub,
        }
    }

    /// HEARTBEAT's `custom_mode` for this mode: `main << 16 | sub << 24`.
    #[must_use]
    pub fn custom_mode(self) -> u32 {
        u32::from(self.main) << 16 | u32::from(self.sub) << 24
    }

    /// The mode a PX4 `custom_mode` encodes (the reserved low 16 bits ignored).
    #[must_use]
    pub fn from_custom_mode(custom_mode: u32) -> Self {
        Self {
            main: ((custom_mode >> 16) & 0xff) as u8,
            sub: ((custom_mode >> 24) & 0xff) as u8,
        }
    }

    /// Is `other` this mode (the sub mode compared only for AUTO)?
    #[must_use]
    pub fn matches(self, other: Self) -> bool {
        self.main == other.main && (self.main != PX4_MAIN_AUTO || self.sub == other.sub)
    }

    /// The PX4 equivalent of a `mode:NAME` step's ArduCopter mode (module doc's
    /// table), `None` when PX4 has none.
    #[must_use]
    pub fn for_copter(mode: CopterMode) -> Option<Self> {
        match mode {
            CopterMode::Land => Some(Self::AUTO_LAND),
            CopterMode::Rtl => Some(Self::AUTO_RTL),
            CopterMode::Loiter => Some(Self::AUTO_LOITER),
            CopterMode::PosHold => Some(Self::POSCTL),
            CopterMode::AltHold => Some(Self::ALTCTL),
            CopterMode::Stabilize
            | CopterMode::Auto
            | CopterMode::Guided
            | CopterMode::Brake
            | CopterMode::SmartRtl => None,
        }
    }

    /// The ArduCopter mode whose equivalent this is (the inverse of
    /// [`Px4Mode::for_copter`]).
    #[must_use]
    pub fn copter(self) -> Option<CopterMode> {
        CopterMode::ALL
            .into_iter()
            .find(|m| Self::for_copter(*m).is_some_and(|p| p.matches(self)))
    }

    /// PX4's name (`AUTO.LAND`, `POSCTL`), or `main.sub` numbers for a mode not named here.
    #[must_use]
    pub fn name(self) -> String {
        let main = match self.main {
            PX4_MAIN_MANUAL => "MANUAL",
            PX4_MAIN_ALTCTL => "ALTCTL",
            PX4_MAIN_POSCTL => "POSCTL",
            PX4_MAIN_AUTO => "AUTO",
            PX4_MAIN_ACRO => "ACRO",
            PX4_MAIN_OFFBOARD => "OFFBOARD",
            PX4_MAIN_STABILIZED => "STABILIZED",
            _ => return format!("{}.{}", self.main, self.sub),
        };
        if self.main != PX4_MAIN_AUTO {
            return main.to_owned();
        }
        let sub = match self.sub {
            PX4_AUTO_READY => "READY",
            PX4_AUTO_TAKEOFF => "TAKEOFF",
            PX4_AUTO_LOITER => "LOITER",
            PX4_AUTO_MISSION => "MISSION",
            PX4_AUTO_RTL => "RTL",
            PX4_AUTO_LAND => "LAND",
            n => return format!("AUTO.{n}"),
        };
        format!("AUTO.{sub}")
    }
}

/// The PX4 spellings accepted in `mode:NAME` besides ArduCopter's: HOLD (= LOITER,
/// AUTO.LOITER), POSCTL (= POSHOLD), ALTCTL (= ALT_HOLD), case-insensitive.
#[must_use]
pub fn copter_mode_alias(name: &str) -> Option<CopterMode> {
    [
        ("HOLD", CopterMode::Loiter),
        ("POSCTL", CopterMode::PosHold),
        ("ALTCTL", CopterMode::AltHold),
    ]
    .into_iter()
    .find(|(alias, _)| alias.eq_ignore_ascii_case(name))
    .map(|(_, m)| m)
}

impl Heartbeat {
    /// Is the sender a PX4 flight stack (MAV_AUTOPILOT_PX4)?
    #[must_use]
    pub fn is_px4(&self) -> bool {
        self.autopilot == MAV_AUTOPILOT_PX4
    }

    /// The PX4 mode, when this is a PX4 heartbeat with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.
    #[must_use]
    pub fn px4_mode(&self) -> Option<Px4Mode> {
        (self.is_px4() && self.base_mode & 1 != 0)
            .then(|| Px4Mode::from_custom_mode(self.custom_mode))
    }
}

/// Which flight stack's parameters and conventions apply (from the HEARTBEAT's
/// `autopilot`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlightStack {
    /// ArduPilot (and anything not PX4: our SITL).
    ArduPilot,
    /// PX4 (MAV_AUTOPILOT_PX4).
    Px4,
}

impl FlightStack {
    /// The stack of a vehicle whose HEARTBEAT says `mav_autopilot`.
    #[must_use]
    pub fn for_autopilot(mav_autopilot: u8) -> Self {
        if mav_autopilot == MAV_AUTOPILOT_PX4 {
            Self::Px4
        } else {
            Self::ArduPilot
        }
    }
}

/// EKF2_GPS_CTRL: EKF2's GNSS aiding bitmask (PX4 `src/modules/ekf2/params_gnss.yaml`:
/// bit 0 lon/lat, bit 1 altitude, bit 2 3D velocity, bit 3 dual-antenna heading;
/// default 7). 0 takes GNSS out of EKF2.
pub const EKF2_GPS_CTRL: &str = "EKF2_GPS_CTRL";
/// EKF2_GPS_CTRL's default (lon/lat, altitude and velocity fused).
pub const EKF2_GPS_CTRL_DEFAULT: i64 = 7;

/// MAV_PARAM_TYPE_INT32.
pub const MAV_PARAM_TYPE_INT32: u8 = 6;
/// MAV_PARAM_TYPE_REAL32.
pub const MAV_PARAM_TYPE_REAL32: u8 = 9;
/// MAV_PARAM_TYPE_REAL64.
pub const MAV_PARAM_TYPE_REAL64: u8 = 10;

/// How an integer parameter's value travels in the float field (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamEncoding {
    /// The integer's bytes in the float (PX4).
    Bytewise,
    /// The integer cast to float (ArduPilot).
    CCast,
}

impl ParamEncoding {
    /// The convention of the autopilot a HEARTBEAT calls `mav_autopilot`.
    #[must_use]
    pub fn for_autopilot(mav_autopilot: u8) -> Self {
        if mav_autopilot == MAV_AUTOPILOT_PX4 {
            Self::Bytewise
        } else {
            Self::CCast
        }
    }

    /// The value of a PARAM_VALUE whose float field is `wire` and type `param_type`.
    #[must_use]
    pub fn decode(self, param_type: u8, wire: f32) -> f64 {
        let is_float = matches!(param_type, MAV_PARAM_TYPE_REAL32 | MAV_PARAM_TYPE_REAL64);
        let whole_cast =
            wire.is_normal() && wire.fract() == 0.0 && wire.abs() < 16_777_216.0 || wire == 0.0;
        match self {
            _ if is_float => f64::from(wire),
            Self::CCast => f64::from(wire),
            Self::Bytewise if whole_cast => f64::from(wire),
            Self::Bytewise => bytewise_int(param_type, wire.to_bits()) as f64,
        }
    }

    /// The float field that carries `value` for a parameter of `param_type`.
    #[must_use]
    pub fn encode(self, param_type: u8, value: i64) -> f32 {
        let is_float = matches!(param_type, MAV_PARAM_TYPE_REAL32 | MAV_PARAM_TYPE_REAL64);
        match self {
            _ if is_float => value as f32,
            Self::CCast => value as f32,
            // The low four bytes: two's complement of the (≤ 32-bit) integer.
            Self::Bytewise => f32::from_bits(value as u32),
        }
    }
}

/// The integer whose bytes are `bits`, as MAV_PARAM_TYPE `param_type` reads them
/// (1 UINT8, 2 INT8, 3 UINT16, 4 INT16, 5 UINT32, 6 INT32).
fn bytewise_int(param_type: u8, bits: u32) -> i64 {
    match param_type {
        1 => i64::from(bits as u8),
        2 => i64::from(bits as u8 as i8),
        3 => i64::from(bits as u16),
        4 => i64::from(bits as u16 as i16),
        5 => i64::from(bits),
        _ => i64::from(bits as i32),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The numbers of PX4's `px4_custom_mode.h` (main modes 1–7; AUTO sub modes 1–6)
    /// and the union's layout (main mode in byte 2, sub mode in byte 3).
    #[test]
    fn custom_modes_are_px4s_published_values() {
        assert_eq!(
            [
                PX4_MAIN_MANUAL,
                PX4_MAIN_ALTCTL,
                PX4_MAIN_POSCTL,
                PX4_MAIN_AUTO,
                PX4_MAIN_ACRO,
                PX4_MAIN_OFFBOARD,
                PX4_MAIN_STABILIZED
            ],
            [1, 2, 3, 4, 5, 6, 7]
        );
        assert_eq!(
            [
                PX4_AUTO_READY,
                PX4_AUTO_TAKEOFF,
                PX4_AUTO_LOITER,
                PX4_AUTO_MISSION,
                PX4_AUTO_RTL,
                PX4_AUTO_LAND
            ],
            [1, 2, 3, 4, 5, 6]
        );
        assert_eq!(Px4Mode::POSCTL.custom_mode(), 3 << 16);
        assert_eq!(Px4Mode::POSCTL.custom_mode(), 196_608);
        assert_eq!(Px4Mode::AUTO_LOITER.custom_mode(), 0x0304_0000);
        assert_eq!(Px4Mode::AUTO_RTL.custom_mode(), 84_148_224);
        assert_eq!(Px4Mode::AUTO_LAND.custom_mode(), 100_925_440);
        for m in [
            Px4Mode::POSCTL,
            Px4Mode::ALTCTL,
            Px4Mode::AUTO_LOITER,
            Px4Mode::AUTO_RTL,
            Px4Mode::AUTO_LAND,
        ] {
            assert_eq!(Px4Mode::from_custom_mode(m.custom_mode()), m);
            // The reserved low bits are ignored.
            assert_eq!(Px4Mode::from_custom_mode(m.custom_mode() | 0xffff), m);
        }
        assert_eq!(Px4Mode::AUTO_LAND.name(), "AUTO.LAND");
        assert_eq!(Px4Mode::POSCTL.name(), "POSCTL");
        assert_eq!(Px4Mode::from_custom_mode(9 << 16).name(), "9.0");
    }

    #[test]
    fn the_mode_table_maps_failsafe_modes_and_refuses_the_rest() {
        assert_eq!(
            Px4Mode::for_copter(CopterMode::Land),
            Some(Px4Mode::AUTO_LAND)
        );
        assert_eq!(
            Px4Mode::for_copter(CopterMode::Rtl),
            Some(Px4Mode::AUTO_RTL)
        );
        assert_eq!(
            Px4Mode::for_copter(CopterMode::Loiter),
            Some(Px4Mode::AUTO_LOITER)
        );
        assert_eq!(
            Px4Mode::for_copter(CopterMode::PosHold),
            Some(Px4Mode::POSCTL)
        );
        for m in [CopterMode::Brake, CopterMode::SmartRtl, CopterMode::Guided] {
            assert_eq!(Px4Mode::for_copter(m), None, "{m:?}");
        }
        for m in CopterMode::ALL {
            if let Some(p) = Px4Mode::for_copter(m) {
                assert_eq!(p.copter(), Some(m));
            }
        }
        assert_eq!(copter_mode_alias("hold"), Some(CopterMode::Loiter));
        assert_eq!(copter_mode_alias("POSCTL"), Some(CopterMode::PosHold));
        assert_eq!(copter_mode_alias("brake"), None);
    }

    #[test]
    fn a_px4_heartbeat_decodes_px4s_modes_and_an_ardupilot_one_does_not() {
        let mut hb = Heartbeat {
            system_id: 1,
            component_id: 1,
            mav_type: 2,
            autopilot: MAV_AUTOPILOT_PX4,
            base_mode: 1 | 128,
            custom_mode: Px4Mode::AUTO_RTL.custom_mode(),
            armed: true,
            system_status: super::SystemStatus::Active,
            mavlink_version: 3,
        };
        assert_eq!(hb.px4_mode(), Some(Px4Mode::AUTO_RTL));
        assert_eq!(hb.copter_mode(), None);
        hb.base_mode = 128;
        assert_eq!(hb.px4_mode(), None, "custom mode not enabled");
        hb.autopilot = 3;
        hb.base_mode = 1;
        assert_eq!(hb.px4_mode(), None);
    }

    #[test]
    fn parameter_values_decode_bytewise_and_c_cast() {
        let bytewise_7 = f32::from_bits(7);
        assert_eq!(
            ParamEncoding::Bytewise.decode(MAV_PARAM_TYPE_INT32, bytewise_7),
            7.0
        );
        assert_eq!(
            ParamEncoding::Bytewise
                .encode(MAV_PARAM_TYPE_INT32, 7)
                .to_bits(),
            7
        );
        assert_eq!(
            ParamEncoding::Bytewise
                .encode(MAV_PARAM_TYPE_INT32, 0)
                .to_bits(),
            0
        );
        // A C-cast value reaching a PX4 client through a bridge.
        assert_eq!(
            ParamEncoding::Bytewise.decode(MAV_PARAM_TYPE_INT32, 7.0),
            7.0
        );
        // Negative and large (EKF2_NOAID_TOUT's 5 s in µs) integers bytewise.
        let minus_one = f32::from_bits((-1i32) as u32);
        assert_eq!(
            ParamEncoding::Bytewise.decode(MAV_PARAM_TYPE_INT32, minus_one),
            -1.0
        );
        let five_s = f32::from_bits(5_000_000);
        assert_eq!(
            ParamEncoding::Bytewise.decode(MAV_PARAM_TYPE_INT32, five_s),
            5_000_000.0
        );
        // Floats are floats under either convention.
        assert_eq!(
            ParamEncoding::Bytewise.decode(MAV_PARAM_TYPE_REAL32, 12.5),
            12.5
        );
        assert_eq!(ParamEncoding::CCast.decode(MAV_PARAM_TYPE_INT32, 7.0), 7.0);
        assert_eq!(ParamEncoding::CCast.encode(MAV_PARAM_TYPE_INT32, 7), 7.0);
        assert_eq!(ParamEncoding::for_autopilot(12), ParamEncoding::Bytewise);
        assert_eq!(ParamEncoding::for_autopilot(3), ParamEncoding::CCast);
    }
}
