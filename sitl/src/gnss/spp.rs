//! Single-point positioning of a real receiver from RINEX 2 data, with the
//! SAME Gauss–Newton solver as the simulator ([`Receiver::solve`], eq 2–7).
//!
//! Per epoch (reception time t_r from the observation file, GPS time):
//! 1. for every GPS satellite with a C1 code pseudorange P and a healthy
//!    broadcast ephemeris within [`SppConfig::max_ephemeris_age_s`] of t_r:
//!    transmission time t_t = t_r − P/c − Δt_sv (Δt_sv iterated twice), the
//!    satellite position and clock at t_t ([`super::ephemeris`], IS-GPS-200
//!    Table 20-IV, relativity and T_GD included);
//! 2. with the current position estimate R: Earth rotation during the flight
//!    τ = ‖S − R‖/c (Sagnac), elevation/azimuth in the local frame at R, the
//!    elevation mask, Klobuchar ionosphere and Saastamoinen troposphere
//!    ([`super::klobuchar`]); the corrected pseudorange fed to eq 1 is
//!    κ = P + c·Δt_sv − I − T;
//! 3. solve; repeat 2–3 (at most [`MAX_PASSES`] times) until R moves less
//!    than 1 mm. The first epoch starts from the Earth's centre (no
//!    corrections in its first pass); later epochs warm-start from the last fix.
//!
//! The receiver clock bias is estimated freely (it wanders by hundreds of km
//! on the test data).

use super::ephemeris::{SatPosClock, earth_rotation};
use super::klobuchar::{klobuchar_m, saastamoinen_m};
use super::rinex::{NavFile, ObsEpoch, ObsFile};
use super::{Fix, Measurement, Receiver, SPEED_OF_LIGHT_M_S, SatState, SolveError};
use crate::geo::{Geodetic, LocalFrame};
use nalgebra::Vector3;

/// Most correction/solve passes per epoch.
pub const MAX_PASSES: usize = 6;

/// Settings of the real-data solution.
#[derive(Debug, Clone, PartialEq)]
pub struct SppConfig {
    /// Elevation mask, degrees. Default 10.
    pub elevation_mask_deg: f64,
    /// Code noise σ for χ², metres. Default 1.
    pub sigma_m: f64,
    /// Largest |t − t_oe| of a usable ephemeris, seconds. Default 7,200.
    pub max_ephemeris_age_s: f64,
    /// Apply the Klobuchar ionosphere (when the nav header has coefficients). Default true.
    pub ionosphere: bool,
    /// Apply the Saastamoinen troposphere. Default true.
    pub troposphere: bool,
}

impl Default for SppConfig {
    fn default() -> Self {
        Self {
            elevation_mask_deg: 10.0,
            sigma_m: 1.0,
            max_ephemeris_age_s: 7_200.0,
            ionosphere: true,
            troposphere: true,
        }
    }
}

/// Why an epoch has no fix.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SppError {
    #[error("observation file has no C1 observations")]
    NoC1,
    #[error("epoch at line {line}: {source}")]
    Solve {
        line: usize,
        #[source]
        source: SolveError,
    },
}

/// The real-data solver: navigation data plus a warm-started [`Receiver`].
#[derive(Debug, Clone)]
pub struct Spp<'a> {
    nav: &'a NavFile,
    cfg: SppConfig,
    receiver: Receiver,
    c1: usize,
    last_pos: Option<Vector3<f64>>,
    sats: Vec<(u8, f64, SatPosClock)>,
    meas: Vec<Measurement>,
}

impl<'a> Spp<'a> {
    /// A solver for the epochs of `obs` with ephemerides from `nav`.
    ///
    /// # Errors
    /// [`SppError::NoC1`] if the observation header lists no C1.
    pub fn new(obs: &ObsFile, nav: &'a NavFile, cfg: SppConfig) -> Result<Self, SppError> {
        let c1 = obs.obs_index("C1").ok_or(SppError::NoC1)?;
        Ok(Self {
            nav,
            receiver: Receiver::new(cfg.sigma_m),
            cfg,
            c1,
            last_pos: None,
            sats: Vec::with_capacity(32),
            meas: Vec::with_capacity(32),
        })
    }

    /// Solve one epoch.
    ///
    /// # Errors
    /// [`SppError::Solve`] (with the epoch's line) when fewer than four usable
    /// satellites remain or the solver fails.
    pub fn solve_epoch(&mut self, ep: &ObsEpoch) -> Result<Fix, SppError> {
        let wrap = |source| SppError::Solve {
            line: ep.line,
            source,
        };
        let t_rx = ep.epoch.gps_seconds();
        self.sats.clear();
        for s in &ep.sats {
            if s.system != 'G' {
                continue;
            }
            let Some(Some(p)) = s.values.get(self.c1).copied() else {
                continue;
            };
            if !(1.0e7..1.0e8).contains(&p) {
                continue;
            }
            let Some(eph) = self.nav.select(s.prn, t_rx, self.cfg.max_ephemeris_age_s) else {
                continue;
            };
            let mut t_tx = t_rx - p / SPEED_OF_LIGHT_M_S;
            let mut clk = 0.0;
            for _ in 0..2 {
                clk = eph.clock_s(t_tx - clk);
            }
            t_tx -= clk;
            self.sats.push((s.prn, p, eph.at(t_tx)));
        }
        let sin_mask = self.cfg.elevation_mask_deg.to_radians().sin();
        let mut est = self.last_pos;
        let mut result = Err(wrap(SolveError::TooFewSatellites { have: 0 }));
        for _ in 0..MAX_PASSES {
            self.meas.clear();
            let local = est.map(|r| {
                let g = Geodetic::from_ecef(&r);
                (r, g, LocalFrame::new(g))
            });
            for (prn, p, sat) in &self.sats {
                let (pos, el, corr_m) = match &local {
                    Some((r, g, frame)) => {
                        let tau = (sat.pos_ecef_m - r).norm() / SPEED_OF_LIGHT_M_S;
                        let s = earth_rotation(&sat.pos_ecef_m, tau);
                        let los = frame.rotate_to_enu(&(s - r));
                        let range = los.norm();
                        let sin_el = los.z / range;
                        if sin_el < sin_mask {
                            continue;
                        }
                        let el = sin_el.asin();
                        let az = los.x.atan2(los.y);
                        let mut corr = 0.0;
                        if self.cfg.ionosphere
                            && let Some(iono) = &self.nav.iono
                        {
                            corr += klobuchar_m(iono, g.lat_rad, g.lon_rad, el, az, t_rx);
                        }
                        if self.cfg.troposphere {
                            corr += saastamoinen_m(g.lat_rad, g.alt_m, el);
                        }
                        (s, el, corr)
                    }
                    None => (sat.pos_ecef_m, 0.0, 0.0),
                };
                self.meas.push(Measurement {
                    sat: SatState {
                        id: *prn,
                        pos_ecef_m: pos,
                        elevation_rad: el,
                    },
                    pseudorange_m: p + SPEED_OF_LIGHT_M_S * sat.clock_s - corr_m,
                });
            }
            let fix = self.receiver.solve(&self.meas).map_err(wrap)?;
            let moved = est.map(|r| (fix.pos_ecef_m - r).norm());
            est = Some(fix.pos_ecef_m);
            let done = local.is_some() && moved.is_some_and(|m| m < 1e-3);
            result = Ok(fix);
            if done {
                break;
            }
        }
        if let Ok(fix) = &result {
            self.last_pos = Some(fix.pos_ecef_m);
        }
        result
    }
}
