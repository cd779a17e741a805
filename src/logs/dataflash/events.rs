//! Events and modes: the firmware named in a `MSG` text, the mode names of ArduCopter
//! and ArduPlane by number, and the split of the log's events into mode changes, arming
//! changes and the origin.

use super::*;

/// A `MSG` text naming the firmware ("ArduCopter V3.3-dev (78b42024)",
/// "APM:Copter V3.4.4-rc1", "ArduPlane V3.1.2beta1").
pub(super) fn is_firmware(s: &str) -> bool {
    let vehicle = [
        "Copter", "Plane", "Rover", "Sub", "Tracker", "Blimp", "Heli",
    ]
    .iter()
    .any(|v| s.contains(v));
    let version = s.split_whitespace().any(|w| {
        w.strip_prefix('V')
            .is_some_and(|r| r.starts_with(|c: char| c.is_ascii_digit()))
    });
    vehicle && version
}

/// The mode-name table for the firmware.
pub(super) fn mode_name(firmware: Option<&str>, number: u32) -> &'static str {
    match firmware {
        Some(f) if f.contains("Plane") => plane_mode_name(number),
        Some(f) if f.contains("Copter") || f.contains("Heli") => copter_mode_name(number),
        _ => None,
    }
    .unwrap_or("")
}

/// ArduCopter `Mode::Number` (`ArduCopter/mode.h`).
pub(super) fn copter_mode_name(n: u32) -> Option<&'static str> {
    Some(match n {
        0 => "STABILIZE",
        1 => "ACRO",
        2 => "ALT_HOLD",
        3 => "AUTO",
        4 => "GUIDED",
        5 => "LOITER",
        6 => "RTL",
        7 => "CIRCLE",
        9 => "LAND",
        11 => "DRIFT",
        13 => "SPORT",
        14 => "FLIP",
        15 => "AUTOTUNE",
        16 => "POSHOLD",
        17 => "BRAKE",
        18 => "THROW",
        19 => "AVOID_ADSB",
        20 => "GUIDED_NOGPS",
        21 => "SMART_RTL",
        22 => "FLOWHOLD",
        23 => "FOLLOW",
        24 => "ZIGZAG",
        25 => "SYSTEMID",
        26 => "AUTOROTATE",
        27 => "AUTO_RTL",
        28 => "TURTLE",
        _ => return None,
    })
}

/// ArduPlane `Mode::Number` (`ArduPlane/mode.h`).
pub(super) fn plane_mode_name(n: u32) -> Option<&'static str> {
    Some(match n {
        0 => "MANUAL",
        1 => "CIRCLE",
        2 => "STABILIZE",
        3 => "TRAINING",
        4 => "ACRO",
        5 => "FLY_BY_WIRE_A",
        6 => "FLY_BY_WIRE_B",
        7 => "CRUISE",
        8 => "AUTOTUNE",
        10 => "AUTO",
        11 => "RTL",
        12 => "LOITER",
        13 => "TAKEOFF",
        14 => "AVOID_ADSB",
        15 => "GUIDED",
        16 => "INITIALISING",
        17 => "QSTABILIZE",
        18 => "QHOVER",
        19 => "QLOITER",
        20 => "QLAND",
        21 => "QRTL",
        22 => "QAUTOTUNE",
        23 => "QACRO",
        24 => "THERMAL",
        25 => "LOITER_ALT_QLAND",
        26 => "AUTOLAND",
        _ => return None,
    })
}

/// Modes, arming changes (from `ARM` when the log has it, else `EV`) and the origin.
pub(super) fn split_events(
    events: Vec<Event>,
    firmware: Option<&str>,
    bad: &mut u64,
) -> (Vec<ModeChange>, Vec<ArmedChange>, Option<LogOrigin>) {
    let mut modes = Vec::new();
    let mut from_arm = Vec::new();
    let mut from_ev = Vec::new();
    let mut ekf_origin = None;
    let mut home = None;
    for e in events {
        let Some(time_us) = e.time_us.filter(|&t| t > 0) else {
            *bad += 1;
            continue;
        };
        match e.kind {
            EventKind::Mode(custom_mode) => modes.push(ModeChange {
                time_us,
                custom_mode,
                name: mode_name(firmware, custom_mode).to_owned(),
            }),
            EventKind::Armed(armed, ArmSource::Arm) => {
                from_arm.push(ArmedChange { time_us, armed })
            }
            EventKind::Armed(armed, ArmSource::Event) => {
                from_ev.push(ArmedChange { time_us, armed })
            }
            EventKind::Origin { kind, origin } => {
                let slot = if kind == 0 {
                    &mut ekf_origin
                } else {
                    &mut home
                };
                if slot.is_none() {
                    *slot = Some(LogOrigin { time_us, ..origin });
                }
            }
        }
    }
    let armed = if from_arm.is_empty() {
        from_ev
    } else {
        from_arm
    };
    let modes = in_time_order(modes, |m| m.time_us, false, bad);
    let armed = in_time_order(armed, |a| a.time_us, false, bad);
    (modes, armed, ekf_origin.or(home))
}
