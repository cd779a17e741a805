//! Model files: the trained actor and critic as safetensors plus a JSON
//! metadata file, and a loader that refuses anything malformed.
//!
//! A model directory holds:
//! - `actor.safetensors`, `critic.safetensors`: f32 little-endian tensors
//!   `fc{k}.weight` `[out, in]` and `fc{k}.bias` `[out]`, k = 1…3 — the
//!   layout of PyTorch `nn.Linear` (y = x·Wᵀ + b), so
//!   `safetensors.torch.load_file` reads them into an `nn.Sequential`
//!   equivalent unchanged (the activations are listed in the metadata);
//! - `model.json` ([`ModelMeta`]): format version, layer shapes and
//!   activations, state scaling, action bounds, reward and training
//!   hyper-parameters, seeds, the command that produced it, the training
//!   time and the nominal critic statistics μ0, σ0 ([`Calibration`]).
//!
//! [`Model::load`] checks, in order: the files exist and parse, the format
//! version, every expected tensor is present with dtype F32 and the shape the
//! metadata states (which must itself be the architecture 9 → H → H → 3 /
//! 12 → H → H → 1), the state scales are positive and finite, the action
//! bounds are the ones the world decodes with, and every value is finite. Each refusal is one line
//! naming the file and the field ([`ModelError`]).

use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use super::arch::{ACTOR_ACTS, CRITIC_ACTS, actor_dims, critic_dims};
use super::state::{ACTION_DIM, RewardParams, STATE_DIM, StateScale};
use crate::nn::{Activation, AdamConfig, Mlp, Scratch};

/// The metadata format this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// File names inside a model directory.
pub const ACTOR_FILE: &str = "actor.safetensors";
/// See [`ACTOR_FILE`].
pub const CRITIC_FILE: &str = "critic.safetensors";
/// See [`ACTOR_FILE`].
pub const META_FILE: &str = "model.json";

/// The shipped model, embedded so the binary works from any directory.
pub mod shipped {
    /// `fixtures/model/actor.safetensors`.
    pub const ACTOR: &[u8] = include_bytes!("../../fixtures/model/actor.safetensors");
    /// `fixtures/model/critic.safetensors`.
    pub const CRITIC: &[u8] = include_bytes!("../../fixtures/model/critic.safetensors");
    /// `fixtures/model/model.json`.
    pub const META: &str = include_str!("../../fixtures/model/model.json");
}

/// One dense layer as described in the metadata.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerMeta {
    /// Weight tensor name.
    pub weight: String,
    /// Bias tensor name.
    pub bias: String,
    /// `[out, in]`.
    pub weight_shape: [usize; 2],
    /// `relu`, `tanh` or `identity`.
    pub activation: String,
}

/// Bounds the tanh action maps to (linear per component).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionBounds {
    /// ρ0 range.
    pub rho0: [f64; 2],
    /// σ0 range.
    pub sigma0: [f64; 2],
    /// θ range, radians.
    pub theta_rad: [f64; 2],
}

impl Default for ActionBounds {
    fn default() -> Self {
        use driftguard_sitl::flow::{RHO0_MAX, RHO0_MIN, SIGMA0_MAX, SIGMA0_MIN};
        Self {
            rho0: [RHO0_MIN, RHO0_MAX],
            sigma0: [SIGMA0_MIN, SIGMA0_MAX],
            theta_rad: [-std::f64::consts::PI, std::f64::consts::PI],
        }
    }
}

/// Nominal critic statistics: q_t = Q(Φ_t, μ(Φ_t)) over every tick of
/// nominal calibration episodes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Mean μ0 of q_t.
    pub mu0: f64,
    /// Standard deviation σ0 of q_t.
    pub sigma0: f64,
    /// Ticks pooled.
    pub samples: usize,
    /// Episodes flown.
    pub episodes: usize,
    /// First world seed (episodes use `seed_base + j`).
    pub seed_base: u64,
    /// Success rate of the calibration episodes.
    pub success_rate: f64,
}

/// The learner's hyper-parameters as `model.json` records them (the
/// `train.ddpg` object; the trainer writes it from its `DdpgConfig`, whose
/// fields it mirrors one for one).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LearnerRecord {
    /// Hidden width H of both networks.
    pub hidden: usize,
    /// Discount γ.
    pub gamma: f32,
    /// Soft target update rate τ.
    pub tau: f32,
    /// Minibatch size.
    pub batch_size: usize,
    /// Actor optimiser.
    pub actor_adam: AdamConfig,
    /// Critic optimiser.
    pub critic_adam: AdamConfig,
    /// Bound of the uniform init of both output layers.
    pub last_layer_init: f32,
}

/// The training schedule as `model.json` records it (the `train` object;
/// the trainer writes it from its `TrainConfig`, whose fields it mirrors one
/// for one). Provenance only: loading a model never depends on it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainingRecord {
    /// Learner hyper-parameters.
    pub ddpg: LearnerRecord,
    /// Episodes trained.
    pub episodes: usize,
    /// Leading episodes with uniformly random actions.
    pub random_episodes: usize,
    /// Exploration σ at the first learning episode.
    pub noise_start: f64,
    /// Exploration σ at the last episode.
    pub noise_end: f64,
    /// Replay capacity.
    pub replay_capacity: usize,
    /// Seed of the learner's RNG streams.
    pub seed: u64,
    /// Episode `i` ran the environment with seed `env_seed_base + i`.
    pub env_seed_base: u64,
}

/// Seed ranges used by the run (see [`crate::agent`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeedRanges {
    /// Training world seeds: `train_base + episode`.
    pub train_base: u64,
    /// Calibration world seeds start here.
    pub calibration_base: u64,
    /// Held-out evaluation seeds start here.
    pub test_base: u64,
}

/// `model.json`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelMeta {
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// Width of Φ (9).
    pub state_dim: usize,
    /// Width of a (3).
    pub action_dim: usize,
    /// Hidden width H.
    pub hidden: usize,
    /// Actor layers, input first.
    pub actor_layers: Vec<LayerMeta>,
    /// Critic layers (input = [Φ, a]), input first.
    pub critic_layers: Vec<LayerMeta>,
    /// State scaling.
    pub state_scale: StateScale,
    /// Action decoding.
    pub action_bounds: ActionBounds,
    /// Reward parameters used in training.
    pub reward: RewardParams,
    /// Training hyper-parameters (DDPG, Adam, schedule, seed).
    pub train: TrainingRecord,
    /// Seed ranges.
    pub seeds: SeedRanges,
    /// Scenario trained on (its source name).
    pub scenario: String,
    /// The exact command that produced the model.
    pub command: String,
    /// Wall-clock training time, seconds (informational).
    pub training_time_s: f64,
    /// Success rate over the last 20 training episodes.
    pub final_success_rate: f64,
    /// Nominal q statistics (absent until calibrated).
    pub calibration: Option<Calibration>,
    /// Detector parameters calibrated for this model (absent until `driftguard
    /// calibrate` has run on it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detectors: Option<DetectorCalibration>,
}

/// The parameters of one BOCPD (Gaussian, known variance) as calibrated:
/// prior N(`mu0`, `sigma0`²), observation variance `obs_var_scale`·`sigma0`²,
/// constant hazard, alarm when the MAP run length ≤ `tau` after `warmup` ticks.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BocpdParams {
    /// Prior mean μ0 of the monitored signal.
    pub mu0: f64,
    /// Its nominal standard deviation σ0.
    pub sigma0: f64,
    /// c in obs_var = c·σ0².
    pub obs_var_scale: f64,
    /// Constant hazard H.
    pub hazard: f64,
    /// Alarm threshold τ on the MAP run length.
    pub tau: u64,
    /// Ticks before an alarm may be raised.
    pub warmup: u64,
}

/// The `detectors` table of `model.json`: detector parameters measured and tuned
/// for this model on nominal and attacked flights of calibration seeds only (never
/// on the test seeds it is scored on), by the command recorded in `command`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorCalibration {
    /// The command that wrote this table.
    pub command: String,
    /// First calibration world seed (flight `j` flies `seed_base + j`).
    pub seed_base: u64,
    /// Nominal calibration flights.
    pub nominal_flights: usize,
    /// Attacked calibration flights (same seeds, attack `attack`).
    pub attacked_flights: usize,
    /// The attack of the attacked flights.
    pub attack: String,
    /// `bocpd_dq`: BOCPD on the critic's increment Δq_t = q_t − q_{t−1}.
    pub bocpd_dq: BocpdParams,
    /// `ins`: BOCPD on the inertial statistic, with the aided filter's GNSS R it was
    /// calibrated with (absent in a table without the check: the monitor then
    /// runs without `ins`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ins: Option<InsParams>,
}

/// `ins`'s calibrated parameters: BOCPD (Gaussian, known variance) on the statistic
/// s_t with prior N(`mu0`, `prior_var_scale`·`sigma0`²), observation variance
/// `obs_var_scale`·`sigma0`², constant hazard, alarm when the MAP run length ≤ `tau`
/// after `warmup` ticks; and the 1σ the aided filter gives each GNSS fix (its R),
/// which the statistic — hence μ0, σ0 — depends on.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InsParams {
    /// Mean μ0 of the nominal statistic.
    pub mu0: f64,
    /// Its nominal standard deviation σ0.
    pub sigma0: f64,
    /// c in obs_var = c·σ0².
    pub obs_var_scale: f64,
    /// k in var0 = k·σ0² (the prior on a segment's mean).
    pub prior_var_scale: f64,
    /// Constant hazard H.
    pub hazard: f64,
    /// Alarm threshold τ on the MAP run length.
    pub tau: u64,
    /// Ticks before an alarm may be raised.
    pub warmup: u64,
    /// The aided filter's GNSS horizontal position 1σ, m.
    pub gnss_r_horizontal_m: f64,
    /// The aided filter's GNSS vertical position 1σ, m.
    pub gnss_r_vertical_m: f64,
    /// The shadow design the statistic (hence μ0, σ0) was measured with. Absent
    /// in a table written before it was stored: [`InsShadowDesign::LEGACY`].
    #[serde(default = "InsShadowDesign::legacy")]
    pub shadows: InsShadowDesign,
    /// Nominal calibration flights the zero-false-alarm rule was checked on
    /// (μ0, σ0 come from the first `nominal_flights` of them). Absent in older
    /// tables: the table's `nominal_flights`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub false_alarm_flights: Option<usize>,
    /// Nominal hovers (100 s, `watch`) added to those flights for the rule:
    /// they reach the shadow generations the missions end before. Absent in a
    /// table whose rule saw missions only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hover_flights: Option<usize>,
    /// Alarm only on a rise of the statistic above μ0 ([`crate::detect::Rising`]).
    /// Absent: false (BOCPD's two-sided alarm, the rule such a table was
    /// calibrated with).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub rising: bool,
    /// The detector watches ln(s + offset) rather than s, μ0 and σ0 being that
    /// of the logarithm ([`crate::detect::LogScale`]; a vehicle profile's choice,
    /// `driftguard calibrate --logs`). Absent: s itself.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub log_offset: Option<f64>,
}

/// The `ins` check's unaided shadows (`docs/nav.md`, "The `ins` check"): N
/// staggered copies of lifetime W compared from age A on, against the oldest
/// or the largest of them, with the published attitude's error considered in
/// their covariance.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InsShadowDesign {
    /// W, a shadow's lifetime, s.
    pub window_s: f64,
    /// N, the number of staggered shadows.
    pub count: usize,
    /// A, the age from which a shadow is compared, s.
    pub min_age_s: f64,
    /// Which of the shadows at least A old gives the statistic.
    pub compare: ShadowCompare,
    /// 1σ of the published roll/pitch error considered, degrees (0 = none).
    pub attitude_tilt_sigma_deg: f64,
    /// 1σ of the published yaw error considered, degrees (0 = none).
    pub attitude_yaw_sigma_deg: f64,
    /// The receiver's horizontal velocity (GPS_RAW_INT `vel`/`cog`) aids the
    /// filter and is compared with the shadows' (`docs/nav.md`, "GNSS
    /// velocity"). Absent: false (the position-only statistic, what a table
    /// without it was calibrated on).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub gnss_velocity: bool,
    /// M, the fixes whose velocity residuals (GNSS − shadow) are averaged in
    /// the statistic's velocity part (`docs/nav.md`, "GNSS velocity"): the
    /// receiver's velocity noise is white from fix to fix and falls as 1/M
    /// in variance, the shadow's error drifts slowly and does not, and a drag
    /// is a step that the mean shows in full after M fixes. Absent: 1 (the fix
    /// alone).
    #[serde(default = "one_fix", skip_serializing_if = "is_one_fix")]
    pub velocity_window: u32,
    /// The age from which a shadow's velocity part is compared, s; None: A, as
    /// its position parts (what a table without it was calibrated on). A young shadow's velocity error is the aided filter's at the
    /// restart plus a few seconds of bias, where its position error still carries
    /// little inertial evidence, and a drag's velocity step is plainest against
    /// it (`docs/nav.md`, "GNSS velocity").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_min_age_s: Option<f64>,
}

fn one_fix() -> u32 {
    1
}

#[allow(clippy::trivially_copy_pass_by_ref)] // serde's skip_serializing_if passes &T
fn is_one_fix(m: &u32) -> bool {
    *m == 1
}

impl InsShadowDesign {
    /// The design of a table without a shadow design: two 12 s shadows, the
    /// oldest compared from 6 s, no attitude term.
    pub const LEGACY: Self = Self {
        window_s: 12.0,
        count: 2,
        min_age_s: 6.0,
        compare: ShadowCompare::Oldest,
        attitude_tilt_sigma_deg: 0.0,
        attitude_yaw_sigma_deg: 0.0,
        gnss_velocity: false,
        velocity_window: 1,
        velocity_min_age_s: None,
    };

    /// The default design (`docs/measurements.md`, "Longer-lived shadows"):
    /// four 32 s shadows staggered by 8 s, the largest compared from 6 s, with
    /// the published attitude's 0.1° roll/pitch and 1° yaw σ
    /// (`docs/sensors.md`) in their covariance, the GNSS velocity compared as
    /// the mean of the last 5 fixes' residuals (`docs/nav.md`, "GNSS velocity").
    pub const DEFAULT: Self = Self {
        window_s: 32.0,
        count: 4,
        min_age_s: 6.0,
        compare: ShadowCompare::Largest,
        attitude_tilt_sigma_deg: 0.1,
        attitude_yaw_sigma_deg: 1.0,
        gnss_velocity: true,
        velocity_window: 5,
        velocity_min_age_s: Some(1.0),
    };

    /// [`Self::LEGACY`] (serde's default for a table without the field).
    #[must_use]
    pub fn legacy() -> Self {
        Self::LEGACY
    }
}

/// Which of the shadows old enough to be compared gives the `ins` statistic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShadowCompare {
    /// The oldest (the earliest restart): with N = 2 and a minimum age of W/2,
    /// the older of two shadows, the compared age W/2..W.
    Oldest,
    /// The largest s_t over them: the youngest shadow started before an onset has
    /// the smallest covariance, so it shows a drag at the most σ.
    Largest,
}

/// Why a model could not be loaded or saved (one line each).
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A file is missing or unreadable.
    #[error("{path}: cannot read: {reason}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        reason: String,
    },
    /// A file could not be written.
    #[error("{path}: cannot write: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        reason: String,
    },
    /// `model.json` is not valid metadata.
    #[error("{file}: invalid metadata: {reason}")]
    Meta {
        /// The file.
        file: String,
        /// The parser's complaint.
        reason: String,
    },
    /// Written by a different format version.
    #[error("{file}: format_version {found}, this build reads {FORMAT_VERSION}")]
    Version {
        /// The file.
        file: String,
        /// Version found.
        found: u32,
    },
    /// Metadata describes another architecture.
    #[error("{file}: {field}: {reason}")]
    Architecture {
        /// The file.
        file: String,
        /// Which field.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A safetensors file is truncated or malformed.
    #[error("{file}: not a valid safetensors file ({reason})")]
    Tensors {
        /// The file.
        file: String,
        /// The decoder's complaint.
        reason: String,
    },
    /// A tensor is missing.
    #[error("{file}: tensor `{tensor}` missing")]
    MissingTensor {
        /// The file.
        file: String,
        /// Tensor name.
        tensor: String,
    },
    /// A tensor has the wrong dtype or shape.
    #[error("{file}: tensor `{tensor}`: {found}, expected F32 {expected:?}")]
    Shape {
        /// The file.
        file: String,
        /// Tensor name.
        tensor: String,
        /// What was found (dtype and shape).
        found: String,
        /// The expected shape.
        expected: Vec<usize>,
    },
    /// A tensor holds NaN or ±∞.
    #[error("{file}: tensor `{tensor}` has a non-finite value at index {index}")]
    NonFinite {
        /// The file.
        file: String,
        /// Tensor name.
        tensor: String,
        /// Flat index of the first bad value.
        index: usize,
    },
}

/// A loaded, checked model: actor, critic, metadata.
#[derive(Debug, Clone)]
pub struct Model {
    /// μ: Φ → a.
    pub actor: Mlp,
    /// Q: [Φ, a] → q.
    pub critic: Mlp,
    /// The metadata.
    pub meta: ModelMeta,
}

fn layer_metas(net: &Mlp) -> Vec<LayerMeta> {
    (0..net.n_layers())
        .map(|l| LayerMeta {
            weight: format!("fc{}.weight", l + 1),
            bias: format!("fc{}.bias", l + 1),
            weight_shape: [net.dims()[l + 1], net.dims()[l]],
            activation: net.activations()[l].name().to_string(),
        })
        .collect()
}

/// Layer metadata of the standard actor and critic for hidden width `h`.
pub fn standard_layers(h: usize) -> (Vec<LayerMeta>, Vec<LayerMeta>) {
    let (a, c) = match (
        Mlp::zeros(&actor_dims(STATE_DIM, ACTION_DIM, h), &ACTOR_ACTS),
        Mlp::zeros(&critic_dims(STATE_DIM, ACTION_DIM, h), &CRITIC_ACTS),
    ) {
        (Ok(a), Ok(c)) => (layer_metas(&a), layer_metas(&c)),
        _ => (Vec::new(), Vec::new()),
    };
    (a, c)
}

fn to_bytes(x: &[f32]) -> Vec<u8> {
    x.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// Serialise a network to safetensors bytes (tensor names `fc{k}.*`).
///
/// # Errors
/// [`ModelError::Tensors`] if the encoder refuses (it should not).
pub fn net_to_safetensors(net: &Mlp, file: &str) -> Result<Vec<u8>, ModelError> {
    let mut bufs = Vec::new();
    for (l, m) in layer_metas(net).into_iter().enumerate() {
        let (w, b) = net.layer(l);
        bufs.push((m.weight, m.weight_shape.to_vec(), to_bytes(w)));
        bufs.push((m.bias, vec![m.weight_shape[0]], to_bytes(b)));
    }
    let views: Result<Vec<(String, TensorView<'_>)>, _> = bufs
        .iter()
        .map(|(n, s, d)| TensorView::new(Dtype::F32, s.clone(), d).map(|v| (n.clone(), v)))
        .collect();
    let views = views.map_err(|e| ModelError::Tensors {
        file: file.to_string(),
        reason: e.to_string(),
    })?;
    safetensors::serialize(views, None).map_err(|e| ModelError::Tensors {
        file: file.to_string(),
        reason: e.to_string(),
    })
}

fn net_from_safetensors(
    bytes: &[u8],
    file: &str,
    layers: &[LayerMeta],
    dims: &[usize],
    acts: &[Activation],
) -> Result<Mlp, ModelError> {
    let st = SafeTensors::deserialize(bytes).map_err(|e| ModelError::Tensors {
        file: file.to_string(),
        reason: e.to_string(),
    })?;
    let mut net = Mlp::zeros(dims, acts).map_err(|e| ModelError::Architecture {
        file: file.to_string(),
        field: "layers".into(),
        reason: e.to_string(),
    })?;
    for (l, m) in layers.iter().enumerate() {
        let w = read_tensor(&st, file, &m.weight, &[dims[l + 1], dims[l]])?;
        let b = read_tensor(&st, file, &m.bias, &[dims[l + 1]])?;
        net.set_layer(l, &w, &b)
            .map_err(|e| ModelError::Architecture {
                file: file.to_string(),
                field: m.weight.clone(),
                reason: e.to_string(),
            })?;
    }
    Ok(net)
}

fn read_tensor(
    st: &SafeTensors<'_>,
    file: &str,
    name: &str,
    shape: &[usize],
) -> Result<Vec<f32>, ModelError> {
    let t = st.tensor(name).map_err(|_| ModelError::MissingTensor {
        file: file.to_string(),
        tensor: name.to_string(),
    })?;
    if t.dtype() != Dtype::F32 || t.shape() != shape {
        return Err(ModelError::Shape {
            file: file.to_string(),
            tensor: name.to_string(),
            found: format!("{:?} {:?}", t.dtype(), t.shape()),
            expected: shape.to_vec(),
        });
    }
    let vals: Vec<f32> = t
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    if let Some(index) = vals.iter().position(|v| !v.is_finite()) {
        return Err(ModelError::NonFinite {
            file: file.to_string(),
            tensor: name.to_string(),
            index,
        });
    }
    Ok(vals)
}

fn check_layers(
    file: &str,
    field: &str,
    got: &[LayerMeta],
    want: &[LayerMeta],
) -> Result<(), ModelError> {
    if got.len() != want.len() {
        return Err(ModelError::Architecture {
            file: file.into(),
            field: field.into(),
            reason: format!("{} layers, expected {}", got.len(), want.len()),
        });
    }
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        if g.weight_shape != w.weight_shape || g.activation != w.activation {
            return Err(ModelError::Architecture {
                file: file.into(),
                field: format!("{field}[{i}]"),
                reason: format!(
                    "shape {:?} {}, expected {:?} {}",
                    g.weight_shape, g.activation, w.weight_shape, w.activation
                ),
            });
        }
    }
    Ok(())
}

impl Model {
    /// Build from raw bytes (`source` names the origin in messages).
    ///
    /// # Errors
    /// Any [`ModelError`] check described in the module docs.
    pub fn from_bytes(
        actor: &[u8],
        critic: &[u8],
        meta_json: &str,
        source: &str,
    ) -> Result<Self, ModelError> {
        let meta_file = format!("{source}/{META_FILE}");
        let meta: ModelMeta = serde_json::from_str(meta_json).map_err(|e| ModelError::Meta {
            file: meta_file.clone(),
            reason: e.to_string(),
        })?;
        if meta.format_version != FORMAT_VERSION {
            return Err(ModelError::Version {
                file: meta_file,
                found: meta.format_version,
            });
        }
        if meta.state_dim != STATE_DIM || meta.action_dim != ACTION_DIM || meta.hidden == 0 {
            return Err(ModelError::Architecture {
                file: meta_file,
                field: "state_dim/action_dim/hidden".into(),
                reason: format!(
                    "{}/{}/{}, expected {STATE_DIM}/{ACTION_DIM}/H>0",
                    meta.state_dim, meta.action_dim, meta.hidden
                ),
            });
        }
        let sc = &meta.state_scale;
        for (field, v) in [
            ("state_scale.surface_m", sc.surface_m),
            ("state_scale.goal_m", sc.goal_m),
            ("state_scale.obstacle_vel_m_s", sc.obstacle_vel_m_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ModelError::Architecture {
                    file: meta_file,
                    field: field.into(),
                    reason: format!("{v} is not a positive finite scale"),
                });
            }
        }
        if meta.action_bounds != ActionBounds::default() {
            // The world decodes actions with fixed bounds (FlowParams::from_action).
            return Err(ModelError::Architecture {
                file: meta_file,
                field: "action_bounds".into(),
                reason: format!(
                    "{:?} differ from this build's {:?}",
                    meta.action_bounds,
                    ActionBounds::default()
                ),
            });
        }
        let (want_a, want_c) = standard_layers(meta.hidden);
        check_layers(&meta_file, "actor_layers", &meta.actor_layers, &want_a)?;
        check_layers(&meta_file, "critic_layers", &meta.critic_layers, &want_c)?;
        let actor = net_from_safetensors(
            actor,
            &format!("{source}/{ACTOR_FILE}"),
            &meta.actor_layers,
            &actor_dims(STATE_DIM, ACTION_DIM, meta.hidden),
            &ACTOR_ACTS,
        )?;
        let critic = net_from_safetensors(
            critic,
            &format!("{source}/{CRITIC_FILE}"),
            &meta.critic_layers,
            &critic_dims(STATE_DIM, ACTION_DIM, meta.hidden),
            &CRITIC_ACTS,
        )?;
        Ok(Self {
            actor,
            critic,
            meta,
        })
    }

    /// Load and check a model directory.
    ///
    /// # Errors
    /// [`ModelError`] naming the first problem found.
    pub fn load(dir: &Path) -> Result<Self, ModelError> {
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read(&path).map_err(|e| ModelError::Read {
                path: path.clone(),
                reason: e.to_string(),
            })
        };
        let actor = read(ACTOR_FILE)?;
        let critic = read(CRITIC_FILE)?;
        let meta = read(META_FILE)?;
        let meta = String::from_utf8(meta).map_err(|e| ModelError::Meta {
            file: dir.join(META_FILE).display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_bytes(&actor, &critic, &meta, &dir.display().to_string())
    }

    /// The model shipped in `fixtures/model/` (embedded in the binary).
    ///
    /// # Errors
    /// Only if the embedded files are broken (a test guards them).
    pub fn shipped() -> Result<Self, ModelError> {
        Self::from_bytes(
            shipped::ACTOR,
            shipped::CRITIC,
            shipped::META,
            "fixtures/model (embedded)",
        )
    }

    /// Write the three files into `dir` (created if needed).
    ///
    /// # Errors
    /// [`ModelError::Write`] on I/O failure.
    pub fn save(&self, dir: &Path) -> Result<(), ModelError> {
        let write = |name: &str, bytes: &[u8]| {
            let path = dir.join(name);
            std::fs::write(&path, bytes).map_err(|e| ModelError::Write {
                path: path.clone(),
                reason: e.to_string(),
            })
        };
        std::fs::create_dir_all(dir).map_err(|e| ModelError::Write {
            path: dir.to_path_buf(),
            reason: e.to_string(),
        })?;
        write(ACTOR_FILE, &net_to_safetensors(&self.actor, ACTOR_FILE)?)?;
        write(CRITIC_FILE, &net_to_safetensors(&self.critic, CRITIC_FILE)?)?;
        let mut json = serde_json::to_string_pretty(&self.meta).map_err(|e| ModelError::Meta {
            file: META_FILE.into(),
            reason: e.to_string(),
        })?;
        json.push('\n');
        write(META_FILE, json.as_bytes())
    }

    /// Rewrite only `model.json` in `dir` (e.g. after adding the detector
    /// calibration); the tensors are left as they are.
    ///
    /// # Errors
    /// [`ModelError::Write`] on I/O failure.
    pub fn save_meta(&self, dir: &Path) -> Result<(), ModelError> {
        let path = dir.join(META_FILE);
        let mut json = serde_json::to_string_pretty(&self.meta).map_err(|e| ModelError::Meta {
            file: META_FILE.into(),
            reason: e.to_string(),
        })?;
        json.push('\n');
        std::fs::write(&path, json.as_bytes()).map_err(|e| ModelError::Write {
            path: path.clone(),
            reason: e.to_string(),
        })
    }

    /// A batch-1, allocation-free evaluator of this model (owns copies of
    /// the networks).
    pub fn policy(&self) -> Policy {
        Policy::new(self.actor.clone(), self.critic.clone())
    }
}

/// The per-tick evaluator: a = μ(Φ), q = Q(Φ, a), owning its networks and
/// preallocated scratch (no allocation after construction), so a daemon can
/// keep one in its state without borrowing the [`Model`].
#[derive(Debug, Clone)]
pub struct Policy {
    actor: Mlp,
    critic: Mlp,
    sa: Scratch,
    sc: Scratch,
    critic_in: Vec<f32>,
    action: [f32; ACTION_DIM],
}

impl Policy {
    /// An evaluator for these networks (9 → … → 3 and 12 → … → 1; other
    /// widths make [`Policy::act`] / [`Policy::q`] return shape errors).
    pub fn new(actor: Mlp, critic: Mlp) -> Self {
        Self {
            sa: actor.scratch(),
            sc: critic.scratch(),
            critic_in: vec![0.0; critic.in_dim()],
            actor,
            critic,
            action: [0.0; ACTION_DIM],
        }
    }

    /// a = μ(Φ).
    ///
    /// # Errors
    /// [`crate::nn::NnError`] if Φ has the wrong width.
    pub fn act(&mut self, phi: &[f32]) -> Result<[f32; ACTION_DIM], crate::nn::NnError> {
        let a = self.actor.forward_one(phi, &mut self.sa)?;
        crate::nn::gemm::check_len("policy actor output", a.len(), ACTION_DIM)?;
        self.action.copy_from_slice(a);
        Ok(self.action)
    }

    /// q = Q(Φ, a).
    ///
    /// # Errors
    /// [`crate::nn::NnError`] on wrong widths.
    pub fn q(&mut self, phi: &[f32], action: &[f32]) -> Result<f32, crate::nn::NnError> {
        crate::nn::gemm::check_len("policy state", phi.len(), STATE_DIM)?;
        crate::nn::gemm::check_len("policy action", action.len(), ACTION_DIM)?;
        crate::nn::gemm::check_len(
            "policy critic input",
            self.critic_in.len(),
            STATE_DIM + ACTION_DIM,
        )?;
        self.critic_in[..STATE_DIM].copy_from_slice(phi);
        self.critic_in[STATE_DIM..].copy_from_slice(action);
        let q = self.critic.forward_one(&self.critic_in, &mut self.sc)?;
        Ok(q.first().copied().unwrap_or(f32::NAN))
    }

    /// (a, q) = (μ(Φ), Q(Φ, μ(Φ))): the action and the critic's value of it.
    ///
    /// # Errors
    /// As [`Policy::act`].
    pub fn act_and_q(
        &mut self,
        phi: &[f32],
    ) -> Result<([f32; ACTION_DIM], f32), crate::nn::NnError> {
        let a = self.act(phi)?;
        let q = self.q(phi, &a)?;
        Ok((a, q))
    }
}
