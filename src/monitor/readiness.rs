//! Readiness of the response policy's fallback: which autopilot parameters each
//! step needs, and what the values read from the autopilot say about them. Pure:
//! the answers come in as a name → value map (`None`: the autopilot did not answer
//! PARAM_REQUEST_READ for it), the findings go out as one line each.
//!
//! PX4's table is in `readiness/px4.rs` ([`needed_params_for`], [`assess_for`] choose
//! by the HEARTBEAT's autopilot). The table below is ArduPilot's (ArduCopter 4.1+, EKF3; parameter values as
//! `AP_NavEKF_Source` and `AP_VisualOdom` document them). Both fallback steps send
//! MAV_CMD_SET_EKF_SOURCE_SET 2, so both read EKF3's source set 2:
//!
//! | step | parameter | accepted | why |
//! |---|---|---|---|
//! | `extnav`, `ekf-source` | AHRS_EKF_TYPE | 3 (EKF3) | source sets are EKF3's |
//! | `extnav`, `ekf-source` | EK3_ENABLE | 1 (Enabled) | |
//! | `extnav` | EK3_SRC2_POSXY | 6 (ExternalNav) | the companion's ODOMETRY is the position |
//! | `extnav` | EK3_SRC2_VELXY | 6 (ExternalNav) or 0 (None) | ODOMETRY carries a velocity; ArduPilot's non-GPS page allows either: with 0 EKF3 navigates on the position alone |
//! | `extnav` | EK3_SRC2_POSZ | 1 (Baro) or 6 (ExternalNav) | ArduPilot's page allows either; a rangefinder height (2) is height above whatever is below |
//! | `extnav` | EK3_SRC2_VELZ | 6 (ExternalNav) or 0 (None) | never 3: GNSS |
//! | `extnav`, `ekf-source` | EK3_SRC2_YAW | 1 (Compass) | 2 and 3 are GNSS yaw, 8 (GSF) is fed by GNSS velocity, 6 (ExternalNav) would take yaw from the companion's ODOMETRY, which carries none (its angle errors are NaN, so EKF3 skips them): no yaw source |
//! | `extnav`, `ekf-source` | EK3_SRC_OPTIONS | bit 0 (FuseAllVelocities) clear | set, EKF3 fuses every set's velocity, source set 1's GNSS velocity included |
//! | `extnav` | VISO_TYPE | 1 (MAVLink) | no backend: ODOMETRY is ignored; 2 (T265) and 3 (VOXL) re-align camera frames that the companion's ODOMETRY (already in the autopilot's local NED frame) does not have |
//! | `ekf-source` | EK3_SRC2_POSXY | 0 (None), 4 (Beacon), 6 (ExternalNav) | never 3: GNSS |
//! | `ekf-source` | EK3_SRC2_VELXY | 0 (None), 5 (OpticalFlow), 6 (ExternalNav), 7 (WheelEncoder) | never 3: GNSS; 4 is not a VELXY source |
//! | `ekf-source` | EK3_SRC2_POSXY and VELXY | not both 0 (None) | the EKF would have nothing to navigate on |
//! | `ekf-source` | EK3_SRC2_POSZ | 1, 2, 4 or 6 | never 0 (none) or 3 (GNSS) |
//! | `ekf-source` | EK3_SRC2_VELZ | 0, 4 or 6 | never 3: GNSS |
//!
//! `alarm` and `mode:NAME` need no parameter: they are always ready.
//!
//! Invariants: an unanswered parameter is [`Finding::Unknown`], never ready; a step
//! is ready only when every parameter it needs was answered with an accepted value;
//! findings come in the policy's step order, then the table's order, so the same
//! answers always give the same lines.

use std::collections::BTreeMap;
use std::fmt;
use std::time::Duration;

use super::response::{Policy, Step};
use crate::link::vocab::FlightStack;

mod px4;

/// A parameter's documented values: (value, meaning).
type Values = &'static [(i32, &'static str)];

const EKF_TYPE: Values = &[(0, "DCM"), (2, "EKF2"), (3, "EKF3"), (11, "ExternalAHRS")];
const ENABLE: Values = &[(0, "Disabled"), (1, "Enabled")];
const POSXY: Values = &[(0, "None"), (3, "GPS"), (4, "Beacon"), (6, "ExternalNav")];
const VELXY: Values = &[
    (0, "None"),
    (3, "GPS"),
    (4, "Beacon"),
    (5, "OpticalFlow"),
    (6, "ExternalNav"),
    (7, "WheelEncoder"),
];
const POSZ: Values = &[
    (0, "None"),
    (1, "Baro"),
    (2, "RangeFinder"),
    (3, "GPS"),
    (4, "Beacon"),
    (6, "ExternalNav"),
];
const VELZ: Values = &[(0, "None"), (3, "GPS"), (4, "Beacon"), (6, "ExternalNav")];
const YAW: Values = &[
    (0, "None"),
    (1, "Compass"),
    (2, "GPS"),
    (3, "GPS with Compass fallback"),
    (6, "ExternalNav"),
    (8, "GSF"),
];
const VISO: Values = &[(0, "None"), (1, "MAVLink"), (2, "IntelT265"), (3, "VOXL")];

/// What a parameter must hold.
#[derive(Debug, Clone, Copy)]
enum Rule {
    /// One of these values (in the order the line names them).
    OneOf(&'static [i32]),
    /// This bit of a bitmask clear (bit, its name).
    BitClear(u32, &'static str),
}

/// One parameter a step needs.
#[derive(Debug, Clone, Copy)]
struct Requirement {
    param: &'static str,
    values: Values,
    rule: Rule,
}

const fn one_of(param: &'static str, values: Values, ok: &'static [i32]) -> Requirement {
    Requirement {
        param,
        values,
        rule: Rule::OneOf(ok),
    }
}

/// EKF3 selected and enabled, FuseAllVelocities clear: both steps.
const EKF3_COMMON: [Requirement; 3] = [
    one_of("AHRS_EKF_TYPE", EKF_TYPE, &[3]),
    one_of("EK3_ENABLE", ENABLE, &[1]),
    Requirement {
        param: "EK3_SRC_OPTIONS",
        values: &[],
        rule: Rule::BitClear(0, "FuseAllVelocities"),
    },
];

/// `extnav`: source set 2 on the companion's ODOMETRY (see the module table).
const EXTNAV: [Requirement; 9] = [
    EKF3_COMMON[0],
    EKF3_COMMON[1],
    one_of("EK3_SRC2_POSXY", POSXY, &[6]),
    one_of("EK3_SRC2_VELXY", VELXY, &[6, 0]),
    one_of("EK3_SRC2_POSZ", POSZ, &[1, 6]),
    one_of("EK3_SRC2_VELZ", VELZ, &[6, 0]),
    one_of("EK3_SRC2_YAW", YAW, &[1]),
    EKF3_COMMON[2],
    one_of("VISO_TYPE", VISO, &[1]),
];

/// `ekf-source`: source set 2 on anything but GNSS (see the module table).
const EKF_SOURCE: [Requirement; 8] = [
    EKF3_COMMON[0],
    EKF3_COMMON[1],
    one_of("EK3_SRC2_POSXY", POSXY, &[0, 4, 6]),
    one_of("EK3_SRC2_VELXY", VELXY, &[0, 5, 6, 7]),
    one_of("EK3_SRC2_POSZ", POSZ, &[1, 2, 4, 6]),
    one_of("EK3_SRC2_VELZ", VELZ, &[0, 4, 6]),
    one_of("EK3_SRC2_YAW", YAW, &[1]),
    EKF3_COMMON[2],
];

fn requirements(step: Step) -> &'static [Requirement] {
    match step {
        Step::ExtNav => &EXTNAV,
        Step::EkfSource => &EKF_SOURCE,
        Step::Alarm | Step::Mode(_) => &[],
    }
}

/// The parameters `policy` needs read, each once, in table order.
#[must_use]
pub fn needed_params(policy: &Policy) -> Vec<&'static str> {
    let mut names: Vec<&'static str> = Vec::new();
    for step in policy.steps() {
        for r in requirements(*step) {
            if !names.contains(&r.param) {
                names.push(r.param);
            }
        }
    }
    names
}

/// The parameters `policy` needs read on `stack`, each once, in table order
/// (ArduPilot's: [`needed_params`]; PX4's: the `px4` table).
#[must_use]
pub fn needed_params_for(policy: &Policy, stack: FlightStack) -> Vec<&'static str> {
    if stack == FlightStack::ArduPilot {
        return needed_params(policy);
    }
    let mut names: Vec<&'static str> = Vec::new();
    for step in policy.steps() {
        for name in px4::params(*step) {
            if !names.contains(name) {
                names.push(name);
            }
        }
    }
    names
}

/// The findings for `policy` on `stack` (ArduPilot's: [`assess`]; PX4's: the `px4`
/// table, the same lines).
#[must_use]
pub fn assess_for(
    policy: &Policy,
    answers: &BTreeMap<String, Option<f32>>,
    waited: Duration,
    stack: FlightStack,
) -> Vec<Finding> {
    match stack {
        FlightStack::ArduPilot => assess(policy, answers, waited),
        FlightStack::Px4 => px4::assess(policy, answers, waited),
    }
}

/// One line of the readiness report.
#[derive(Debug, Clone, PartialEq)]
pub enum Finding {
    /// Every parameter the step needs was answered with an accepted value.
    Ready {
        /// The step.
        step: Step,
    },
    /// A parameter holds a value the step cannot work with.
    NotReady {
        /// The step.
        step: Step,
        /// The parameter.
        param: &'static str,
        /// Its value, as the autopilot answered it.
        value: f32,
        /// What it must be, in words (`6 (ExternalNav)`).
        needs: String,
        /// What its value means (`None`, `GPS`, `FuseAllVelocities set`).
        meaning: String,
    },
    /// The autopilot did not answer PARAM_REQUEST_READ for the parameter.
    Unknown {
        /// The step.
        step: Step,
        /// The parameter.
        param: &'static str,
        /// How long the answer was waited for.
        waited: Duration,
    },
}

impl Finding {
    /// The step the finding is about.
    #[must_use]
    pub fn step(&self) -> Step {
        match self {
            Self::Ready { step } | Self::NotReady { step, .. } | Self::Unknown { step, .. } => {
                *step
            }
        }
    }

    /// Is this a problem (not ready or unknown)?
    #[must_use]
    pub fn is_problem(&self) -> bool {
        !matches!(self, Self::Ready { .. })
    }
}

/// A parameter value as ArduPilot shows it: integers without a fraction.
fn show_value(v: f32) -> String {
    if v.is_finite() && v.fract() == 0.0 && v.abs() < 1.0e9 {
        format!("{}", v as i64)
    } else {
        format!("{v}")
    }
}

impl fmt::Display for Finding {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Ready { step } => write!(f, "{} ready", step.spec()),
            Self::NotReady {
                step,
                param,
                value,
                needs,
                meaning,
            } => write!(
                f,
                "{} not ready: {param} = {} ({meaning}), needs {needs}",
                step.spec(),
                show_value(*value)
            ),
            Self::Unknown {
                step,
                param,
                waited,
            } => write!(
                f,
                "{} unknown: {param} not answered in {} s",
                step.spec(),
                show_value(waited.as_secs_f32())
            ),
        }
    }
}

fn meaning_of(values: Values, v: i32) -> &'static str {
    values
        .iter()
        .find(|(x, _)| *x == v)
        .map_or("not a documented value", |(_, m)| m)
}

fn needs_text(r: &Requirement) -> String {
    match r.rule {
        Rule::OneOf(ok) => {
            let words: Vec<String> = ok
                .iter()
                .map(|&v| format!("{v} ({})", meaning_of(r.values, v)))
                .collect();
            match words.split_last() {
                Some((last, [])) => last.clone(),
                Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
                None => String::new(),
            }
        }
        Rule::BitClear(bit, name) => format!("bit {bit} ({name}) clear"),
    }
}

/// The finding of `r` for `value` (None: accepted).
fn check(step: Step, r: &Requirement, value: f32) -> Option<Finding> {
    // ArduPilot's integer parameters travel as floats cast from the integer; a
    // fractional or non-finite value is no documented value of any of them.
    let int = (value.is_finite() && value.fract() == 0.0 && value.abs() < 1.0e9)
        .then_some(value as i64)
        .and_then(|v| i32::try_from(v).ok());
    let (ok, meaning) = match (r.rule, int) {
        (_, None) => (false, "not an integer".to_owned()),
        (Rule::OneOf(accepted), Some(v)) => {
            (accepted.contains(&v), meaning_of(r.values, v).to_owned())
        }
        (Rule::BitClear(bit, name), Some(v)) => {
            let set = (i64::from(v) >> bit) & 1 == 1;
            (
                !set,
                format!("{name} {}", if set { "set" } else { "clear" }),
            )
        }
    };
    (!ok).then(|| Finding::NotReady {
        step,
        param: r.param,
        value,
        needs: needs_text(r),
        meaning,
    })
}

/// `ekf-source`'s joint rule: source set 2 must have a horizontal source.
fn horizontal_source(step: Step, answers: &BTreeMap<String, Option<f32>>) -> Option<Finding> {
    let get = |n: &str| answers.get(n).copied().flatten();
    match (get("EK3_SRC2_POSXY"), get("EK3_SRC2_VELXY")) {
        (Some(p), Some(v)) if p == 0.0 && v == 0.0 => Some(Finding::NotReady {
            step,
            param: "EK3_SRC2_POSXY",
            value: p,
            needs: "4 (Beacon) or 6 (ExternalNav) while EK3_SRC2_VELXY = 0: source set 2 has no horizontal source".to_owned(),
            meaning: "None".to_owned(),
        }),
        _ => None,
    }
}

/// The findings for `policy` given the autopilot's `answers` (name → value, `None`
/// or absent: not answered within `waited`): per step in policy order, either one
/// [`Finding::Ready`] or one line per problem.
#[must_use]
pub fn assess(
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
        for r in requirements(step) {
            match answers.get(r.param).copied().flatten() {
                None => findings.push(Finding::Unknown {
                    step,
                    param: r.param,
                    waited,
                }),
                Some(v) => findings.extend(check(step, r, v)),
            }
        }
        if step == Step::EkfSource {
            findings.extend(horizontal_source(step, answers));
        }
        if findings.len() == before {
            findings.push(Finding::Ready { step });
        }
    }
    findings
}

/// The one-line summary of a set of findings: `fallback ready: extnav, ekf-source`,
/// or which steps are not ready or unknown, and which are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Summary {
    /// Steps ready.
    pub ready: Vec<String>,
    /// Steps with a parameter set wrong.
    pub not_ready: Vec<String>,
    /// Steps with no wrong parameter but one not answered.
    pub unknown: Vec<String>,
}

impl Summary {
    /// Summarise `findings`.
    #[must_use]
    pub fn of(findings: &[Finding]) -> Self {
        let mut s = Self {
            ready: Vec::new(),
            not_ready: Vec::new(),
            unknown: Vec::new(),
        };
        let mut steps: Vec<Step> = Vec::new();
        for f in findings {
            if !steps.contains(&f.step()) {
                steps.push(f.step());
            }
        }
        for step in steps {
            let mine = findings.iter().filter(|f| f.step() == step);
            let spec = step.spec();
            if mine.clone().any(|f| matches!(f, Finding::NotReady { .. })) {
                s.not_ready.push(spec);
            } else if mine.clone().any(|f| matches!(f, Finding::Unknown { .. })) {
                s.unknown.push(spec);
            } else {
                s.ready.push(spec);
            }
        }
        s
    }

    /// Every step ready?
    #[must_use]
    pub fn all_ready(&self) -> bool {
        self.not_ready.is_empty() && self.unknown.is_empty()
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.all_ready() {
            return write!(f, "fallback ready: {}", self.ready.join(", "));
        }
        let mut parts = Vec::new();
        if !self.not_ready.is_empty() {
            parts.push(format!("not ready: {}", self.not_ready.join(", ")));
        }
        if !self.unknown.is_empty() {
            parts.push(format!("unknown: {}", self.unknown.join(", ")));
        }
        if !self.ready.is_empty() {
            parts.push(format!("ready: {}", self.ready.join(", ")));
        }
        write!(f, "fallback {}", parts.join("; "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const WAIT: Duration = Duration::from_secs(3);

    /// A vehicle configured for `extnav` (the SITL's defaults).
    fn good() -> BTreeMap<String, Option<f32>> {
        [
            ("AHRS_EKF_TYPE", 3.0),
            ("EK3_ENABLE", 1.0),
            ("EK3_SRC2_POSXY", 6.0),
            ("EK3_SRC2_VELXY", 6.0),
            ("EK3_SRC2_POSZ", 1.0),
            ("EK3_SRC2_VELZ", 0.0),
            ("EK3_SRC2_YAW", 1.0),
            ("EK3_SRC_OPTIONS", 0.0),
            ("VISO_TYPE", 1.0),
        ]
        .into_iter()
        .map(|(n, v)| (n.to_owned(), Some(v)))
        .collect()
    }

    fn with(name: &str, v: f32) -> BTreeMap<String, Option<f32>> {
        let mut a = good();
        a.insert(name.to_owned(), Some(v));
        a
    }

    fn lines(policy: &str, answers: &BTreeMap<String, Option<f32>>) -> Vec<String> {
        let p = Policy::parse(policy).unwrap();
        assess(&p, answers, WAIT)
            .iter()
            .map(ToString::to_string)
            .collect()
    }

    #[test]
    fn a_correctly_set_vehicle_is_ready_for_the_default_chain() {
        let p = Policy::parse("extnav,ekf-source,mode:land").unwrap();
        let f = assess(&p, &good(), WAIT);
        assert!(f.iter().all(|f| !f.is_problem()), "{f:?}");
        assert_eq!(
            f.iter().map(ToString::to_string).collect::<Vec<_>>(),
            ["extnav ready", "ekf-source ready", "mode:LAND ready"]
        );
        assert_eq!(
            Summary::of(&f).to_string(),
            "fallback ready: extnav, ekf-source, mode:LAND"
        );
    }

    /// Each wrong parameter of the table, one line naming it, for `extnav`.
    #[test]
    fn each_wrong_parameter_is_named_in_one_line() {
        let cases: [(&str, f32, &str); 12] = [
            (
                "EK3_SRC2_POSXY",
                0.0,
                "extnav not ready: EK3_SRC2_POSXY = 0 (None), needs 6 (ExternalNav)",
            ),
            (
                "EK3_SRC2_POSXY",
                3.0,
                "extnav not ready: EK3_SRC2_POSXY = 3 (GPS), needs 6 (ExternalNav)",
            ),
            (
                "EK3_SRC2_VELXY",
                3.0,
                "extnav not ready: EK3_SRC2_VELXY = 3 (GPS), needs 6 (ExternalNav) or 0 (None)",
            ),
            (
                "EK3_SRC2_POSZ",
                3.0,
                "extnav not ready: EK3_SRC2_POSZ = 3 (GPS), needs 1 (Baro) or 6 (ExternalNav)",
            ),
            (
                "EK3_SRC2_VELZ",
                3.0,
                "extnav not ready: EK3_SRC2_VELZ = 3 (GPS), needs 6 (ExternalNav) or 0 (None)",
            ),
            (
                "EK3_SRC2_YAW",
                8.0,
                "extnav not ready: EK3_SRC2_YAW = 8 (GSF), needs 1 (Compass)",
            ),
            (
                "EK3_SRC2_YAW",
                2.0,
                "extnav not ready: EK3_SRC2_YAW = 2 (GPS), needs 1 (Compass)",
            ),
            (
                "EK3_SRC2_YAW",
                6.0,
                "extnav not ready: EK3_SRC2_YAW = 6 (ExternalNav), needs 1 (Compass)",
            ),
            (
                "EK3_SRC_OPTIONS",
                1.0,
                "extnav not ready: EK3_SRC_OPTIONS = 1 (FuseAllVelocities set), needs bit 0 (FuseAllVelocities) clear",
            ),
            (
                "VISO_TYPE",
                0.0,
                "extnav not ready: VISO_TYPE = 0 (None), needs 1 (MAVLink)",
            ),
            (
                "AHRS_EKF_TYPE",
                2.0,
                "extnav not ready: AHRS_EKF_TYPE = 2 (EKF2), needs 3 (EKF3)",
            ),
            (
                "EK3_ENABLE",
                0.0,
                "extnav not ready: EK3_ENABLE = 0 (Disabled), needs 1 (Enabled)",
            ),
        ];
        for (name, v, want) in cases {
            assert_eq!(lines("extnav", &with(name, v)), [want], "{name} = {v}");
        }
    }

    #[test]
    fn the_other_accepted_values_are_ready() {
        for (name, v) in [
            ("EK3_SRC2_VELXY", 0.0),
            ("EK3_SRC2_POSZ", 6.0),
            ("EK3_SRC2_VELZ", 6.0),
            ("EK3_SRC_OPTIONS", 2.0),
        ] {
            assert_eq!(lines("extnav", &with(name, v)), ["extnav ready"], "{name}");
        }
    }

    #[test]
    fn ekf_source_refuses_gnss_in_source_set_2() {
        assert_eq!(
            lines("ekf-source", &with("EK3_SRC2_POSXY", 3.0)),
            [
                "ekf-source not ready: EK3_SRC2_POSXY = 3 (GPS), needs 0 (None), 4 (Beacon) or 6 (ExternalNav)"
            ]
        );
        assert_eq!(
            lines("ekf-source", &with("EK3_SRC2_VELZ", 3.0)),
            [
                "ekf-source not ready: EK3_SRC2_VELZ = 3 (GPS), needs 0 (None), 4 (Beacon) or 6 (ExternalNav)"
            ]
        );
        // Optical flow only is a non-GNSS set 2; VISO_TYPE is extnav's alone.
        let mut flow = with("EK3_SRC2_POSXY", 0.0);
        flow.insert("EK3_SRC2_VELXY".to_owned(), Some(5.0));
        flow.insert("VISO_TYPE".to_owned(), Some(0.0));
        assert_eq!(lines("ekf-source", &flow), ["ekf-source ready"]);
    }

    #[test]
    fn ekf_source_with_no_horizontal_source_is_not_ready() {
        let mut a = with("EK3_SRC2_POSXY", 0.0);
        a.insert("EK3_SRC2_VELXY".to_owned(), Some(0.0));
        let l = lines("ekf-source", &a);
        assert_eq!(l.len(), 1, "{l:?}");
        assert!(
            l[0].starts_with("ekf-source not ready: EK3_SRC2_POSXY = 0 (None), needs 4 (Beacon)"),
            "{l:?}"
        );
    }

    #[test]
    fn an_unanswered_parameter_is_unknown_never_ready() {
        let mut a = good();
        a.insert("EK3_SRC2_POSXY".to_owned(), None);
        a.remove("VISO_TYPE");
        let p = Policy::parse("extnav,mode:rtl").unwrap();
        let f = assess(&p, &a, WAIT);
        let l: Vec<String> = f.iter().map(ToString::to_string).collect();
        assert_eq!(
            l,
            [
                "extnav unknown: EK3_SRC2_POSXY not answered in 3 s",
                "extnav unknown: VISO_TYPE not answered in 3 s",
                "mode:RTL ready",
            ]
        );
        let s = Summary::of(&f);
        assert!(!s.all_ready());
        assert_eq!(s.to_string(), "fallback unknown: extnav; ready: mode:RTL");
        // Nothing answered at all.
        let none = assess(&p, &BTreeMap::new(), WAIT);
        assert_eq!(none.iter().filter(|f| f.is_problem()).count(), 9);
    }

    #[test]
    fn not_ready_outranks_unknown_in_the_summary_and_values_print_as_read() {
        let mut a = with("VISO_TYPE", 0.0);
        a.insert("EK3_SRC2_POSZ".to_owned(), None);
        a.insert("EK3_SRC2_YAW".to_owned(), Some(1.5));
        let p = Policy::parse("extnav,ekf-source").unwrap();
        let f = assess(&p, &a, WAIT);
        let l: Vec<String> = f.iter().map(ToString::to_string).collect();
        assert!(
            l.contains(
                &"extnav not ready: EK3_SRC2_YAW = 1.5 (not an integer), needs 1 (Compass)"
                    .to_owned()
            ),
            "{l:?}"
        );
        assert_eq!(
            Summary::of(&f).to_string(),
            "fallback not ready: extnav, ekf-source"
        );
    }

    #[test]
    fn alarm_and_modes_need_no_parameter() {
        assert!(needed_params(&Policy::parse("alarm").unwrap()).is_empty());
        assert!(needed_params(&Policy::parse("mode:land").unwrap()).is_empty());
        assert_eq!(
            lines("mode:brake,alarm", &BTreeMap::new()),
            ["mode:BRAKE ready", "alarm ready"]
        );
        let names = needed_params(&Policy::parse("extnav,ekf-source,mode:land").unwrap());
        assert_eq!(names.len(), 9, "{names:?}");
        assert!(names.iter().all(|n| n.len() <= 16));
    }
}
