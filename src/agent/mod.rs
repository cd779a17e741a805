//! The runtime agent: what the daemon's tick and the evaluation need of
//! it. State Φ (eq 9), action decoding and reward (eq 10–12) in [`state`],
//! the actor/critic architecture in [`arch`], model files and the per-tick
//! evaluator ([`Policy`]) in [`model`]. Training (the environment over the
//! SITL world, DDPG, whole episodes) is offline, in the `train` module.
//!
//! Seed ranges (disjoint, so nothing is evaluated on seeds it was trained or
//! calibrated on): training episode `i` of a run with `--seed k` flies world
//! seed [`TRAIN_SEED_BASE`]` + k·`[`TRAIN_SEEDS_PER_RUN`]` + i`; calibration uses
//! [`CALIBRATION_SEED_BASE`]` + j`; evaluation (`driftguard fly`) defaults to
//! [`TEST_SEED_BASE`]` + j`.

pub mod arch;
pub mod model;
pub mod state;

pub use model::{
    BocpdParams, Calibration, DetectorCalibration, InsParams, Model, ModelError, ModelMeta, Policy,
};
pub use state::{
    ACTION_DIM, RewardParams, RewardTerms, STATE_DIM, StateScale, build_state, flow_params, reward,
    state_is_finite,
};

/// First world seed of training runs.
pub const TRAIN_SEED_BASE: u64 = 0;
/// World seeds reserved per training seed (episodes per run must stay below).
pub const TRAIN_SEEDS_PER_RUN: u64 = 100_000;
/// First world seed of the calibration episodes (μ0, σ0 of q).
pub const CALIBRATION_SEED_BASE: u64 = 900_000_000;
/// First world seed of held-out evaluation episodes.
pub const TEST_SEED_BASE: u64 = 1_000_000_000;

/// World seed of training episode `episode` of the run seeded `seed`.
pub fn train_env_seed_base(seed: u64) -> u64 {
    TRAIN_SEED_BASE + seed.wrapping_mul(TRAIN_SEEDS_PER_RUN)
}
