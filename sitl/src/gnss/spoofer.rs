//! The spoofer: eq 13–14 and an attack library.
//! CONTRACT STUB: the GNSS work replaces the bodies; keep the names.

use super::Measurement;
use crate::geo::LocalFrame;
use crate::rng::Rng;
use nalgebra::Vector3;
use serde::Deserialize;

/// The attacks, by their command-line names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttackKind {
    /// The paper's drift, eq 13–14 (`drift`).
    Drift,
    Jump,
    ConstVelocity,
    SmoothDrift,
    Altitude,
    TimePush,
    Partial,
    Replay,
}

/// Every attack's parameters (the scenario's `[attack]` table); the command
/// line picks which attack runs.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AttackParams {
    /// Onset step t_start.
    pub onset_step: u32,
    /// T_drift in steps (the paper's 50).
    pub duration_steps: u32,
    /// P_tar, local ENU metres (the paper's origin).
    pub target_enu_m: [f64; 3],
}

/// What the spoofer knows this tick.
#[derive(Debug, Clone, Copy)]
pub struct SpoofContext {
    pub step: u32,
    pub t_s: f64,
    /// True position, local ENU metres.
    pub truth_enu_m: Vector3<f64>,
    /// The receiver clock bias b the spoofer aligns to, metres.
    pub clock_bias_m: f64,
    /// Code noise σ, metres.
    pub sigma_m: f64,
}

/// The spoofer.
#[derive(Debug, Clone)]
pub struct Spoofer {
    pub kind: AttackKind,
    _frame: LocalFrame,
}

impl Spoofer {
    /// A spoofer for `kind` with the scenario's parameters.
    pub fn new(kind: AttackKind, _params: &AttackParams, frame: &LocalFrame) -> Self {
        Self {
            kind,
            _frame: *frame,
        }
    }

    /// Is the attack active at `step`?
    pub fn active(&self, _step: u32) -> bool {
        todo!("issue 2: spoofer")
    }

    /// Rewrite this tick's pseudoranges in place.
    pub fn apply(&mut self, _ctx: &SpoofContext, _meas: &mut Vec<Measurement>, _rng: &mut Rng) {
        todo!("issue 2: spoofer")
    }
}
