//! driftguard: a MAVLink companion-computer monitor that catches drift-evasive
//! GNSS spoofing by running Bayesian online change-point detection (BOCPD) on
//! the value estimates of a DDPG critic (Panda & Guo), and commands a fallback.
//!
//! Map of the modules (`docs/architecture.md` draws them and their import arrows):
//! - [`nn`]: small MLPs and the LSTM cell on f32 slices with `matrixmultiply`, Adam.
//! - [`agent`]: the runtime agent: state Φ (eq 9), reward (eq 10–12), the
//!   actor/critic architecture, model files (safetensors + JSON), the policy.
//! - [`train`]: DDPG, replay buffer, noise schedule; the environment over the
//!   SITL world, whole episodes, training and calibration of the agent.
//! - [`detect`]: BOCPD (Algorithm 1), Page-Hinkley, signal thresholds, LSTM-AE.
//! - [`link`]: MAVLink: a mavlink-free vocabulary ([`link::vocab`]) apart from the
//!   codec and the I/O, which are the only code that names a MAVLink type.
//! - [`logs`]: flight logs (ArduPilot DataFlash, PX4 ULog) read into the link's
//!   vocabulary, and the timeline an autopilot would have streamed for them.
//! - [`monitor`]: the pure tick (telemetry → decision), the one detector factory,
//!   the response policy, the watchdog and the decision log; no I/O.
//! - [`daemon`]: the sans-IO daemon core, its tokio shell and the brain that loads
//!   the model and detectors.
//! - [`eval`]: the in-process evaluation (calibration, jobs, metrics, report, figures).
//! - [`plot`]: PNG figures (training curve, q distributions) with an embedded font.
//! - [`stats`]: mean and standard deviation, the one helper the crate shares.
//! - [`time`]: one type per time base (the monitor's clock, the vehicle's), so that
//!   a mix-up does not compile.
//! - [`config`]: the monitor's TOML config + flag overrides, validated (fails closed).
//! - [`cli`]: the command line (the edge; `anyhow` lives only there).

pub mod agent;
pub mod cli;
pub mod config;
pub mod daemon;
pub mod detect;
pub mod eval;
pub mod link;
pub mod logs;
pub mod monitor;
pub mod nav;
pub mod nn;
pub mod plot;
pub mod stats;
pub mod time;
pub mod train;
