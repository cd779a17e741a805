//! Satellites (GPS-like sky or pseudolites) and the receiver clock.
//! CONTRACT STUB: the GNSS work replaces the bodies; keep the names.

use super::{GnssError, SatState};
use crate::geo::LocalFrame;
use crate::rng::Rng;
use nalgebra::Vector3;
use serde::Deserialize;

/// Which sky.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// GPS-like: circular orbits of radius 26,560 km, six planes, moving with time.
    Gps,
    /// Local ground/elevated transmitters ("pseudo-satellites").
    Pseudolites,
}

/// Constellation settings (the scenario's `[gnss]` table holds them).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstellationConfig {
    pub preset: Preset,
    /// Elevation mask, degrees.
    pub elevation_mask_deg: f64,
}

/// Receiver clock model settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClockConfig {
    /// Initial bias b, metres (c·seconds).
    pub bias0_m: f64,
    /// Drift rate, metres per second.
    pub drift_m_per_s: f64,
    /// Random-walk density of the drift, m/s per sqrt(s).
    pub drift_noise_m_per_s_sqrt_s: f64,
}

/// The sky.
#[derive(Debug, Clone)]
pub struct Constellation {
    _frame: LocalFrame,
}

impl Constellation {
    /// Build the sky for `frame`'s home.
    ///
    /// # Errors
    /// A configuration that cannot give a usable sky.
    pub fn new(
        _cfg: &ConstellationConfig,
        frame: &LocalFrame,
        _rng: &mut Rng,
    ) -> Result<Self, GnssError> {
        Ok(Self { _frame: *frame })
    }

    /// Satellites above the mask at `t_s`, seen from `receiver_ecef`, sorted by id.
    pub fn visible(&self, _t_s: f64, _receiver_ecef: &Vector3<f64>, out: &mut Vec<SatState>) {
        out.clear();
        todo!("issue 2: constellation")
    }
}

/// The receiver's clock: bias b (metres) that drifts.
#[derive(Debug, Clone)]
pub struct ReceiverClock {
    bias_m: f64,
}

impl ReceiverClock {
    /// A clock from its config.
    pub fn new(cfg: &ClockConfig, _rng: &mut Rng) -> Self {
        Self {
            bias_m: cfg.bias0_m,
        }
    }
    /// Current bias, metres.
    pub fn bias_m(&self) -> f64 {
        self.bias_m
    }
    /// Advance by `dt_s`.
    pub fn step(&mut self, _dt_s: f64, _rng: &mut Rng) {
        todo!("issue 2: clock")
    }
}
