//! The response policy on PX4: which steps PX4 can do. `mode:NAME` steps are sent as
//! their PX4 equivalents ([`crate::link::vocab::Px4Mode::for_copter`]: LAND, RTL,
//! LOITER/HOLD, POSHOLD/POSCTL, ALT_HOLD/ALTCTL); the others have none. When the
//! autopilot is known to be PX4 before the start (`driftguard monitor --autopilot
//! px4`), such a step refuses the configuration ([`check_policy`]); otherwise the
//! daemon says it at the vehicle's first PX4 HEARTBEAT and the chain falls to the next
//! step there (`daemon::core`, PX4 section). `alarm`, `extnav` and `ekf-source` work on
//! both (on PX4 the last two turn GNSS off with EKF2_GPS_CTRL).

use super::response::{Policy, Step};
use crate::link::vocab::Px4Mode;

/// A policy step PX4 cannot do.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "response policy: {step} has no PX4 equivalent (PX4 takes LAND, RTL, LOITER or HOLD, POSHOLD or POSCTL, ALT_HOLD or ALTCTL)"
)]
pub struct NoPx4Equivalent {
    /// The step (`mode:BRAKE`).
    pub step: String,
}

/// The `mode:NAME` steps of `policy` that PX4 has no equivalent for, in order.
#[must_use]
pub fn unsupported_steps(policy: &Policy) -> Vec<Step> {
    policy
        .steps()
        .iter()
        .copied()
        .filter(|s| matches!(s, Step::Mode(m) if Px4Mode::for_copter(*m).is_none()))
        .collect()
}

/// Refuse a policy with a step PX4 cannot do (the first one named).
///
/// # Errors
/// [`NoPx4Equivalent`] naming the step.
pub fn check_policy(policy: &Policy) -> Result<(), NoPx4Equivalent> {
    match unsupported_steps(policy).first() {
        Some(s) => Err(NoPx4Equivalent { step: s.spec() }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_refuses_modes_it_has_no_equivalent_for_and_takes_its_own_names() {
        let ok = Policy::parse("extnav,ekf-source,mode:hold,mode:posctl,mode:rtl,mode:land")
            .unwrap_or_else(|e| unreachable!("{e}"));
        assert_eq!(check_policy(&ok), Ok(()));
        assert_eq!(
            ok.spec(),
            "extnav,ekf-source,mode:LOITER,mode:POSHOLD,mode:RTL,mode:LAND"
        );
        let bad = Policy::parse("extnav,mode:brake,mode:smart_rtl")
            .unwrap_or_else(|e| unreachable!("{e}"));
        let e = check_policy(&bad).err();
        assert_eq!(e.as_ref().map(|e| e.step.as_str()), Some("mode:BRAKE"));
        assert_eq!(unsupported_steps(&bad).len(), 2);
    }
}
