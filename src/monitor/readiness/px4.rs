//! PX4's readiness table (EKF2; parameter names, bits and defaults as PX4's
//! `src/modules/ekf2/*.yaml` and `src/modules/mavlink` define them). On PX4 both
//! fallback steps take GNSS out of EKF2 with PARAM_SET EKF2_GPS_CTRL = 0
//! ([`crate::link::vocab::px4`]); `extnav` then fuses the companion's ODOMETRY as
//! external vision:
//!
//! | step | parameter | accepted | why |
//! |---|---|---|---|
//! | `extnav`, `ekf-source` | EKF2_GPS_CTRL | bit 0 (Lon/lat) set | GNSS is fused now (default 7): the value the alarm's PARAM_SET 0 replaces and the clear restores |
//! | `extnav` | EKF2_EV_CTRL | bit 0 (Horizontal position) set | the companion's ODOMETRY is the position (bit 2, 3D velocity, is fused too when set; default 0: nothing) |
//! | `extnav`, `ekf-source` | EKF2_HGT_REF | 0 (Barometric pressure) or 1 (GNSS); 3 (Vision) only with EKF2_EV_CTRL bit 1 | with GNSS out EKF2 falls back from a GNSS reference to the baro; a range sensor (2) is height above whatever is below; Vision without vertical vision fusion has no height at all |
//! | `extnav` | EKF2_EV_DELAY | 0 to 200 ms | beyond EKF2_DELAY_MAX's default 200 ms the samples fall outside EKF2's buffer |
//! | `extnav` | MAV_ODOM_LP | 0, or absent | 1 streams the fused vision pose back onto the link (a debug loopback); PX4 v1.14 removed it, so no answer is no problem |
//! | `ekf-source` | EKF2_NOAID_TOUT | ≥ 5000000 µs (5 s, the default) | with GNSS out and no other aiding EKF2 dead-reckons this long, then reports no horizontal position |

use std::collections::BTreeMap;
use std::time::Duration;

use super::{Finding, show_value};
use crate::monitor::response::{Policy, Step};

/// The parameters a step needs on PX4, in table order.
pub(super) fn params(step: Step) -> &'static [&'static str] {
    match step {
        Step::ExtNav => &[
            "EKF2_GPS_CTRL",
            "EKF2_EV_CTRL",
            "EKF2_HGT_REF",
            "EKF2_EV_DELAY",
            "MAV_ODOM_LP",
        ],
        Step::EkfSource => &["EKF2_GPS_CTRL", "EKF2_HGT_REF", "EKF2_NOAID_TOUT"],
        Step::Alarm | Step::Mode(_) => &[],
    }
}

/// A parameter no answer to which is fine (removed in recent PX4 versions).
fn optional(param: &str) -> bool {
    param == "MAV_ODOM_LP"
}

fn bit(v: f32, n: u32) -> bool {
    v.is_finite() && v.fract() == 0.0 && ((v as i64) >> n) & 1 == 1
}

fn hgt_ref_meaning(v: f32) -> &'static str {
    match show_value(v).as_str() {
        "0" => "Barometric pressure",
        "1" => "GNSS",
        "2" => "Range sensor",
        "3" => "Vision",
        _ => "not a documented value",
    }
}

/// The finding for `param` = `v` under `step` (None: accepted); `answers` for the
/// joint rule of EKF2_HGT_REF with EKF2_EV_CTRL.
fn check(
    step: Step,
    param: &'static str,
    v: f32,
    answers: &BTreeMap<String, Option<f32>>,
) -> Option<Finding> {
    let not = |needs: &str, meaning: String| {
        Some(Finding::NotReady {
            step,
            param,
            value: v,
            needs: needs.to_owned(),
            meaning,
        })
    };
    match param {
        "EKF2_GPS_CTRL" if !bit(v, 0) => not(
            "bit 0 (Lon/lat) set: GNSS fused now",
            "Lon/lat not fused".to_owned(),
        ),
        "EKF2_EV_CTRL" if !bit(v, 0) => not(
            "bit 0 (Horizontal position) set",
            "Horizontal position not fused".to_owned(),
        ),
        "EKF2_HGT_REF" => {
            let ev_vertical = answers
                .get("EKF2_EV_CTRL")
                .copied()
                .flatten()
                .is_some_and(|e| bit(e, 1));
            let ok = v == 0.0 || v == 1.0 || (v == 3.0 && ev_vertical);
            if ok {
                return None;
            }
            not(
                "0 (Barometric pressure) or 1 (GNSS); 3 (Vision) only with EKF2_EV_CTRL bit 1 (Vertical position)",
                hgt_ref_meaning(v).to_owned(),
            )
        }
        "EKF2_EV_DELAY" if !(0.0..=200.0).contains(&v) => not("0 to 200 ms", "ms".to_owned()),
        "MAV_ODOM_LP" if v != 0.0 => not("0 (off)", "loopback on".to_owned()),
        "EKF2_NOAID_TOUT" if v.is_nan() || v < 5_000_000.0 => not(
            "at least 5000000 us (5 s, the default)",
            format!("{} s of dead reckoning", show_value(v / 1e6)),
        ),
        _ => None,
    }
}

/// PX4's findings for `policy` (as [`super::assess`] for ArduPilot).
pub(super) fn assess(
    policy: &Policy,
    answers: &BTreeMap<String, Option<f32>>,
    waited: Duration,
) -> Vec<Finding> {
    let mut findings = Vec::new();
    let mut seen: Vec<Step> = Vec::new();
    for &step in policy.steps() {
        if seen.contains(&step) {
            continue;
        }
        seen.push(step);
        let before = findings.len();
        for &param in params(step) {
            match answers.get(param).copied().flatten() {
                None if optional(param) => {}
                None => findings.push(Finding::Unknown {
                    step,
                    param,
                    waited,
                }),
                Some(v) => findings.extend(check(step, param, v, answers)),
            }
        }
        if findings.len() == before {
            findings.push(Finding::Ready { step });
        }
    }
    findings
}

#[cfg(test)]
mod tests {
    use super::*;

    const WAIT: Duration = Duration::from_secs(3);

    /// A PX4 vehicle set up for the default chain: GNSS fused (7), external vision's
    /// horizontal position and velocity (5), baro height, 20 ms delay, no loopback,
    /// the default 5 s of dead reckoning.
    fn good() -> BTreeMap<String, Option<f32>> {
        [
            ("EKF2_GPS_CTRL", 7.0),
            ("EKF2_EV_CTRL", 5.0),
            ("EKF2_HGT_REF", 0.0),
            ("EKF2_EV_DELAY", 20.0),
            ("MAV_ODOM_LP", 0.0),
            ("EKF2_NOAID_TOUT", 5_000_000.0),
        ]
        .into_iter()
        .map(|(n, v)| (n.to_owned(), Some(v)))
        .collect()
    }

    fn lines(policy: &str, answers: &BTreeMap<String, Option<f32>>) -> Vec<String> {
        let p = Policy::parse(policy).unwrap();
        assess(&p, answers, WAIT)
            .iter()
            .map(ToString::to_string)
            .collect()
    }

    fn with(name: &str, v: f32) -> BTreeMap<String, Option<f32>> {
        let mut a = good();
        a.insert(name.to_owned(), Some(v));
        a
    }

    #[test]
    fn a_correctly_set_px4_vehicle_is_ready() {
        assert_eq!(
            lines("extnav,ekf-source,mode:land", &good()),
            ["extnav ready", "ekf-source ready", "mode:LAND ready"]
        );
        // MAV_ODOM_LP is gone from PX4 v1.14: no answer is no problem.
        let mut a = good();
        a.remove("MAV_ODOM_LP");
        assert_eq!(lines("extnav", &a), ["extnav ready"]);
        // Vision height with vertical vision fusion is intended.
        let mut a = with("EKF2_HGT_REF", 3.0);
        a.insert("EKF2_EV_CTRL".to_owned(), Some(7.0));
        assert_eq!(lines("extnav", &a), ["extnav ready"]);
    }

    /// Each wrong parameter of PX4's table, one line naming it.
    #[test]
    fn each_wrong_px4_parameter_is_named_in_one_line() {
        let cases: [(&str, &str, f32, &str); 7] = [
            (
                "extnav",
                "EKF2_EV_CTRL",
                0.0,
                "extnav not ready: EKF2_EV_CTRL = 0 (Horizontal position not fused), needs bit 0 (Horizontal position) set",
            ),
            (
                "extnav",
                "EKF2_GPS_CTRL",
                0.0,
                "extnav not ready: EKF2_GPS_CTRL = 0 (Lon/lat not fused), needs bit 0 (Lon/lat) set: GNSS fused now",
            ),
            (
                "extnav",
                "EKF2_HGT_REF",
                3.0,
                "extnav not ready: EKF2_HGT_REF = 3 (Vision), needs 0 (Barometric pressure) or 1 (GNSS); 3 (Vision) only with EKF2_EV_CTRL bit 1 (Vertical position)",
            ),
            (
                "extnav",
                "EKF2_HGT_REF",
                2.0,
                "extnav not ready: EKF2_HGT_REF = 2 (Range sensor), needs 0 (Barometric pressure) or 1 (GNSS); 3 (Vision) only with EKF2_EV_CTRL bit 1 (Vertical position)",
            ),
            (
                "extnav",
                "EKF2_EV_DELAY",
                350.0,
                "extnav not ready: EKF2_EV_DELAY = 350 (ms), needs 0 to 200 ms",
            ),
            (
                "extnav",
                "MAV_ODOM_LP",
                1.0,
                "extnav not ready: MAV_ODOM_LP = 1 (loopback on), needs 0 (off)",
            ),
            (
                "ekf-source",
                "EKF2_NOAID_TOUT",
                1_000_000.0,
                "ekf-source not ready: EKF2_NOAID_TOUT = 1000000 (1 s of dead reckoning), needs at least 5000000 us (5 s, the default)",
            ),
        ];
        for (policy, name, v, want) in cases {
            assert_eq!(lines(policy, &with(name, v)), [want], "{name} = {v}");
        }
    }

    #[test]
    fn an_unanswered_px4_parameter_is_unknown() {
        let mut a = good();
        a.insert("EKF2_EV_CTRL".to_owned(), None);
        assert_eq!(
            lines("extnav", &a),
            ["extnav unknown: EKF2_EV_CTRL not answered in 3 s"]
        );
    }
}
