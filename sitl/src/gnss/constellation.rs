//! Satellites (a GPS-like sky or local pseudolites) and the receiver clock.
//!
//! Role: give the world the transmitter positions S_i of eq 1 at any epoch and
//! the receiver clock bias b that eq 1 adds to every pseudorange.
//!
//! - [`Preset::Gps`]: circular orbits of radius 26,560 km in six planes
//!   (right ascensions 60° apart, 55° inclination, a Walker-style phase offset
//!   between neighbouring planes), period half a sidereal day, rotated into
//!   ECEF by the Earth rotation rate of IS-GPS-200 (ω_e = 7.2921151467e-5
//!   rad/s). With the default 6 × 6 = 36 satellites and a 10° mask, 8–12 are
//!   above the mask almost all the time at mid latitudes (tested).
//! - [`Preset::Pseudolites`]: transmitters fixed in the local ENU frame (the
//!   paper's "pseudo-satellites"), several of them high on masts/aerostats so
//!   that the vertical geometry is usable; converted to ECEF once.
//!
//! Invariants: [`Constellation::visible`] is deterministic, allocation-free
//! (it reuses the caller's `Vec`), returns satellites sorted by id, and costs
//! two `sin_cos` calls per epoch plus a few flops per satellite (angle
//! addition instead of per-satellite trigonometry).

use super::{GnssError, SatState};
use crate::geo::{LocalFrame, WGS84_E2};
use crate::rng::{self, Rng};
use nalgebra::Vector3;
use serde::Deserialize;

/// GPS orbit radius, metres (circular-orbit approximation of the GPS semi-major axis).
pub const GPS_ORBIT_RADIUS_M: f64 = 26_560_000.0;
/// Sidereal day, seconds (IERS conventions).
pub const SIDEREAL_DAY_S: f64 = 86_164.090_5;
/// Earth rotation rate ω_e, rad/s (IS-GPS-200, WGS84 value).
pub const EARTH_ROTATION_RAD_S: f64 = 7.292_115_146_7e-5;
/// GPS orbital inclination, degrees.
pub const GPS_INCLINATION_DEG: f64 = 55.0;

/// Which sky.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// GPS-like: circular orbits of radius 26,560 km, six planes, moving with time.
    Gps,
    /// Local ground/elevated transmitters ("pseudo-satellites").
    Pseudolites,
}

/// Constellation settings (the scenario's `[gnss]` table holds them). Every
/// field has a documented default, so a scenario may give only what it changes.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConstellationConfig {
    /// Which sky. Default `gps`.
    pub preset: Preset,
    /// Elevation mask, degrees. Default 10. Must lie in [−90, 90).
    pub elevation_mask_deg: f64,
    /// GPS preset: satellites per orbital plane (six planes). Default 6.
    pub sats_per_plane: u8,
    /// GPS preset: time of the sky at the world's t = 0, seconds. `None`
    /// (default) draws it uniformly over one sidereal day from the RNG, so each
    /// seed flies under a different geometry.
    pub sky_time_offset_s: Option<f64>,
    /// Pseudolites preset: transmitter positions, local ENU metres. Empty
    /// (default) means the built-in layout [`DEFAULT_PSEUDOLITES_ENU_M`].
    pub pseudolites_enu_m: Vec<[f64; 3]>,
}

impl Default for ConstellationConfig {
    fn default() -> Self {
        Self {
            preset: Preset::Gps,
            elevation_mask_deg: 10.0,
            sats_per_plane: 6,
            sky_time_offset_s: None,
            pseudolites_enu_m: Vec::new(),
        }
    }
}

/// The built-in pseudolite layout, local ENU metres: eight masts/aerostats on
/// a ring 1.2–2 km out at heights 650–1,300 m, plus one aerostat nearly
/// overhead at 2 km, so that all of them sit above a 12° mask for a vehicle
/// flying below 200 m within 500 m of home.
pub const DEFAULT_PSEUDOLITES_ENU_M: [[f64; 3]; 9] = [
    [0.0, 1_500.0, 800.0],
    [1_060.7, 1_060.7, 700.0],
    [2_000.0, 0.0, 1_300.0],
    [1_060.7, -1_060.7, 750.0],
    [0.0, -1_800.0, 1_000.0],
    [-1_272.8, -1_272.8, 900.0],
    [-2_000.0, 0.0, 1_200.0],
    [-848.5, 848.5, 650.0],
    [150.0, 100.0, 2_000.0],
];

/// Receiver clock model settings. b(t+dt) = b + d·dt, d(t+dt) = d + q·√dt·w
/// with w ~ N(0, 1): the bias integrates a drift rate that random-walks.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClockConfig {
    /// Initial bias b, metres (c·seconds). Default 3,000 m (≈ 10 µs).
    pub bias0_m: f64,
    /// Initial drift rate d, metres per second. Default 0.5 m/s (≈ 1.7 ns/s, a TCXO).
    pub drift_m_per_s: f64,
    /// Random-walk density q of the drift, m/s per √s. Default 0.01. Must be ≥ 0.
    pub drift_noise_m_per_s_sqrt_s: f64,
}

impl Default for ClockConfig {
    fn default() -> Self {
        Self {
            bias0_m: 3_000.0,
            drift_m_per_s: 0.5,
            drift_noise_m_per_s_sqrt_s: 0.01,
        }
    }
}

impl ClockConfig {
    /// Check the values.
    ///
    /// # Errors
    /// A non-finite value or a negative noise density, naming the field.
    pub fn validate(&self) -> Result<(), GnssError> {
        finite("clock.bias0_m", self.bias0_m)?;
        finite("clock.drift_m_per_s", self.drift_m_per_s)?;
        finite(
            "clock.drift_noise_m_per_s_sqrt_s",
            self.drift_noise_m_per_s_sqrt_s,
        )?;
        if self.drift_noise_m_per_s_sqrt_s < 0.0 {
            return Err(GnssError::Config {
                field: "clock.drift_noise_m_per_s_sqrt_s",
                reason: format!("must be >= 0, got {}", self.drift_noise_m_per_s_sqrt_s),
            });
        }
        Ok(())
    }
}

fn finite(field: &'static str, v: f64) -> Result<(), GnssError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(GnssError::Config {
            field,
            reason: format!("must be finite, got {v}"),
        })
    }
}

/// One circular orbit, precomputed so that an epoch costs no trigonometry.
#[derive(Debug, Clone, Copy)]
struct Orbit {
    id: u8,
    /// cos/sin of the argument of latitude at sky time 0.
    cos_u0: f64,
    sin_u0: f64,
    /// cos/sin of the right ascension of the ascending node at sky time 0.
    cos_raan0: f64,
    sin_raan0: f64,
}

/// A transmitter fixed in ECEF.
#[derive(Debug, Clone, Copy)]
struct Fixed {
    id: u8,
    pos_ecef_m: Vector3<f64>,
}

#[derive(Debug, Clone)]
enum Sky {
    Gps {
        orbits: Vec<Orbit>,
        cos_i: f64,
        sin_i: f64,
        /// Mean motion n, rad/s.
        mean_motion_rad_s: f64,
        t0_s: f64,
    },
    Fixed(Vec<Fixed>),
}

/// The sky.
#[derive(Debug, Clone)]
pub struct Constellation {
    frame: LocalFrame,
    sky: Sky,
    sin_mask: f64,
}

impl Constellation {
    /// Build the sky for `frame`'s home. The GPS preset draws its sky time
    /// offset from `rng` unless the config fixes it; pseudolites draw nothing.
    ///
    /// # Errors
    /// A mask outside [−90, 90), zero or more than 42 satellites per plane,
    /// non-finite numbers, or fewer than four pseudolites.
    pub fn new(
        cfg: &ConstellationConfig,
        frame: &LocalFrame,
        rng: &mut Rng,
    ) -> Result<Self, GnssError> {
        finite("gnss.elevation_mask_deg", cfg.elevation_mask_deg)?;
        if !(-90.0..90.0).contains(&cfg.elevation_mask_deg) {
            return Err(GnssError::Config {
                field: "gnss.elevation_mask_deg",
                reason: format!("must lie in [-90, 90), got {}", cfg.elevation_mask_deg),
            });
        }
        let sky = match cfg.preset {
            Preset::Gps => {
                let k = usize::from(cfg.sats_per_plane);
                if k == 0 || k > 42 {
                    return Err(GnssError::Config {
                        field: "gnss.sats_per_plane",
                        reason: format!("must lie in 1..=42, got {k}"),
                    });
                }
                let t0_s = match cfg.sky_time_offset_s {
                    Some(t) => {
                        finite("gnss.sky_time_offset_s", t)?;
                        t
                    }
                    None => rng::uniform_in(rng, 0.0, SIDEREAL_DAY_S),
                };
                const PLANES: usize = 6;
                let total = PLANES * k;
                let mut orbits = Vec::with_capacity(total);
                for p in 0..PLANES {
                    let raan = (p as f64) * std::f64::consts::TAU / PLANES as f64;
                    for s in 0..k {
                        // Walker delta pattern total/6/1: in-plane spacing 2π/k,
                        // neighbouring planes shifted by 2π/total.
                        let u0 = (s as f64) * std::f64::consts::TAU / k as f64
                            + (p as f64) * std::f64::consts::TAU / total as f64;
                        let (sin_u0, cos_u0) = u0.sin_cos();
                        let (sin_raan0, cos_raan0) = raan.sin_cos();
                        orbits.push(Orbit {
                            // total ≤ 252 by the check above.
                            id: u8::try_from(p * k + s + 1).unwrap_or(u8::MAX),
                            cos_u0,
                            sin_u0,
                            cos_raan0,
                            sin_raan0,
                        });
                    }
                }
                let (sin_i, cos_i) = GPS_INCLINATION_DEG.to_radians().sin_cos();
                Sky::Gps {
                    orbits,
                    cos_i,
                    sin_i,
                    mean_motion_rad_s: 2.0 * std::f64::consts::TAU / SIDEREAL_DAY_S,
                    t0_s,
                }
            }
            Preset::Pseudolites => {
                let enu: Vec<[f64; 3]> = if cfg.pseudolites_enu_m.is_empty() {
                    DEFAULT_PSEUDOLITES_ENU_M.to_vec()
                } else {
                    cfg.pseudolites_enu_m.clone()
                };
                if enu.len() < 4 || enu.len() > 255 {
                    return Err(GnssError::Config {
                        field: "gnss.pseudolites_enu_m",
                        reason: format!("need 4..=255 transmitters, got {}", enu.len()),
                    });
                }
                let mut fixed = Vec::with_capacity(enu.len());
                for (i, p) in enu.iter().enumerate() {
                    if p.iter().any(|v| !v.is_finite()) {
                        return Err(GnssError::Config {
                            field: "gnss.pseudolites_enu_m",
                            reason: format!("transmitter {i} is not finite"),
                        });
                    }
                    fixed.push(Fixed {
                        id: u8::try_from(i + 1).unwrap_or(u8::MAX),
                        pos_ecef_m: frame.enu_to_ecef(&Vector3::new(p[0], p[1], p[2])),
                    });
                }
                Sky::Fixed(fixed)
            }
        };
        Ok(Self {
            frame: *frame,
            sky,
            sin_mask: cfg.elevation_mask_deg.to_radians().sin(),
        })
    }

    /// The local frame the sky was built for.
    pub fn frame(&self) -> &LocalFrame {
        &self.frame
    }

    /// Number of transmitters in the sky (visible or not).
    pub fn len(&self) -> usize {
        match &self.sky {
            Sky::Gps { orbits, .. } => orbits.len(),
            Sky::Fixed(f) => f.len(),
        }
    }

    /// Whether the sky has no transmitters (never, for a built sky).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Satellites above the mask at `t_s`, seen from `receiver_ecef`, sorted
    /// by id. `out` is cleared and refilled (no allocation once it has grown).
    pub fn visible(&self, t_s: f64, receiver_ecef: &Vector3<f64>, out: &mut Vec<SatState>) {
        out.clear();
        // Ellipsoid normal at the receiver (exact on the ellipsoid, < 1e-6 rad
        // off at flight altitudes): the local "up" for elevations.
        let up = Vector3::new(
            receiver_ecef.x,
            receiver_ecef.y,
            receiver_ecef.z / (1.0 - WGS84_E2),
        );
        let up_norm = up.norm();
        let up = if up_norm > 0.0 {
            up / up_norm
        } else {
            Vector3::z()
        };
        let sin_mask = self.sin_mask;
        let mut push = |id: u8, s: Vector3<f64>| {
            let los = s - receiver_ecef;
            let d = los.dot(&up);
            let r2 = los.norm_squared();
            // sin el ≥ sin mask without a square root for the rejected ones.
            let above = if sin_mask >= 0.0 {
                d >= 0.0 && d * d >= sin_mask * sin_mask * r2
            } else {
                d >= 0.0 || d * d <= sin_mask * sin_mask * r2
            };
            if !above || r2 <= 0.0 {
                return;
            }
            let sin_el = d / r2.sqrt();
            out.push(SatState {
                id,
                pos_ecef_m: s,
                elevation_rad: sin_el.clamp(-1.0, 1.0).asin(),
            });
        };
        match &self.sky {
            Sky::Gps {
                orbits,
                cos_i,
                sin_i,
                mean_motion_rad_s,
                t0_s,
            } => {
                let t = t0_s + t_s;
                // Argument of latitude u = u0 + n t; node in ECEF Ω' = Ω0 − ω_e t.
                let (s_nt, c_nt) = (mean_motion_rad_s * t).sin_cos();
                let (s_wt, c_wt) = (EARTH_ROTATION_RAD_S * t).sin_cos();
                for o in orbits {
                    let cu = o.cos_u0 * c_nt - o.sin_u0 * s_nt;
                    let su = o.sin_u0 * c_nt + o.cos_u0 * s_nt;
                    let co = o.cos_raan0 * c_wt + o.sin_raan0 * s_wt;
                    let so = o.sin_raan0 * c_wt - o.cos_raan0 * s_wt;
                    let xp = cu;
                    let yp = su * cos_i;
                    let s = Vector3::new(
                        GPS_ORBIT_RADIUS_M * (xp * co - yp * so),
                        GPS_ORBIT_RADIUS_M * (xp * so + yp * co),
                        GPS_ORBIT_RADIUS_M * su * sin_i,
                    );
                    push(o.id, s);
                }
            }
            Sky::Fixed(fixed) => {
                for f in fixed {
                    push(f.id, f.pos_ecef_m);
                }
            }
        }
    }
}

/// The receiver's clock: bias b (metres) that drifts (see [`ClockConfig`]).
#[derive(Debug, Clone)]
pub struct ReceiverClock {
    bias_m: f64,
    drift_m_per_s: f64,
    noise_m_per_s_sqrt_s: f64,
}

impl ReceiverClock {
    /// A clock from its config (draws nothing; the RNG is for future models).
    pub fn new(cfg: &ClockConfig, _rng: &mut Rng) -> Self {
        Self {
            bias_m: cfg.bias0_m,
            drift_m_per_s: cfg.drift_m_per_s,
            noise_m_per_s_sqrt_s: cfg.drift_noise_m_per_s_sqrt_s,
        }
    }

    /// Current bias b, metres.
    pub fn bias_m(&self) -> f64 {
        self.bias_m
    }

    /// Current drift rate, metres per second.
    pub fn drift_m_per_s(&self) -> f64 {
        self.drift_m_per_s
    }

    /// Advance by `dt_s` (one Gaussian draw when the noise density is > 0).
    pub fn step(&mut self, dt_s: f64, rng: &mut Rng) {
        self.bias_m += self.drift_m_per_s * dt_s;
        if self.noise_m_per_s_sqrt_s > 0.0 && dt_s > 0.0 {
            self.drift_m_per_s += self.noise_m_per_s_sqrt_s * dt_s.sqrt() * rng::gaussian(rng);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::Geodetic;

    fn home() -> LocalFrame {
        LocalFrame::new(Geodetic::from_deg(52.07, -0.63, 110.0))
    }

    #[test]
    fn gps_orbit_radius_and_sorted_ids() {
        let f = home();
        let cfg = ConstellationConfig::default();
        let c = Constellation::new(&cfg, &f, &mut rng::seeded(1)).unwrap();
        assert_eq!(c.len(), 36);
        let mut out = Vec::new();
        c.visible(100.0, &f.home_ecef(), &mut out);
        assert!(out.windows(2).all(|w| w[0].id < w[1].id));
        for s in &out {
            assert!((s.pos_ecef_m.norm() - GPS_ORBIT_RADIUS_M).abs() < 1e-3);
            assert!(s.elevation_rad >= 10f64.to_radians() - 1e-12);
        }
    }

    #[test]
    fn gps_moves_with_time() {
        let f = home();
        let cfg = ConstellationConfig {
            sky_time_offset_s: Some(0.0),
            ..ConstellationConfig::default()
        };
        let c = Constellation::new(&cfg, &f, &mut rng::seeded(1)).unwrap();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        c.visible(0.0, &f.home_ecef(), &mut a);
        c.visible(1.0, &f.home_ecef(), &mut b);
        let sa = a.iter().find(|s| s.id == b[0].id).unwrap();
        let speed = (b[0].pos_ecef_m - sa.pos_ecef_m).norm();
        // Inertial speed ≈ 3.87 km/s; ECEF speed is between 1.5 and 4.5 km/s.
        assert!((1_500.0..4_500.0).contains(&speed), "speed {speed}");
    }

    #[test]
    fn gps_8_to_12_visible_at_home_latitude() {
        let f = home();
        let cfg = ConstellationConfig {
            sky_time_offset_s: Some(0.0),
            ..ConstellationConfig::default()
        };
        let c = Constellation::new(&cfg, &f, &mut rng::seeded(1)).unwrap();
        let mut out = Vec::new();
        let (mut inside, mut total, mut min, mut max) = (0, 0, usize::MAX, 0);
        let mut t = 0.0;
        while t < SIDEREAL_DAY_S {
            c.visible(t, &f.home_ecef(), &mut out);
            let n = out.len();
            min = min.min(n);
            max = max.max(n);
            if (8..=12).contains(&n) {
                inside += 1;
            }
            total += 1;
            t += 60.0;
        }
        let frac = f64::from(inside) / f64::from(total);
        assert!(
            frac >= 0.95,
            "only {frac} of epochs in 8..=12 (min {min}, max {max})"
        );
        assert!(min >= 7, "min {min}");
    }

    #[test]
    fn pseudolites_all_visible_near_home() {
        let f = home();
        let cfg = ConstellationConfig {
            preset: Preset::Pseudolites,
            ..ConstellationConfig::default()
        };
        let c = Constellation::new(&cfg, &f, &mut rng::seeded(1)).unwrap();
        let mut out = Vec::new();
        for corner in [
            [500.0, 0.0],
            [0.0, 500.0],
            [-500.0, 0.0],
            [0.0, -500.0],
            [353.6, 353.6],
        ] {
            for up in [0.0, 200.0] {
                let p = f.enu_to_ecef(&Vector3::new(corner[0], corner[1], up));
                c.visible(5.0, &p, &mut out);
                assert_eq!(
                    out.len(),
                    DEFAULT_PSEUDOLITES_ENU_M.len(),
                    "at {corner:?} {up}"
                );
                assert!(out.iter().all(|s| s.elevation_rad > 12f64.to_radians()));
            }
        }
        let back = f.ecef_to_enu(&out[2].pos_ecef_m);
        assert!((back - Vector3::new(2_000.0, 0.0, 1_300.0)).norm() < 1e-6);
    }

    #[test]
    fn bad_configs_refused_naming_the_field() {
        let f = home();
        let bad = ConstellationConfig {
            elevation_mask_deg: 95.0,
            ..ConstellationConfig::default()
        };
        let e = Constellation::new(&bad, &f, &mut rng::seeded(1)).unwrap_err();
        assert!(matches!(
            e,
            GnssError::Config {
                field: "gnss.elevation_mask_deg",
                ..
            }
        ));
        let bad = ConstellationConfig {
            preset: Preset::Pseudolites,
            pseudolites_enu_m: vec![[0.0, 0.0, 100.0]; 3],
            ..ConstellationConfig::default()
        };
        let e = Constellation::new(&bad, &f, &mut rng::seeded(1)).unwrap_err();
        assert!(matches!(
            e,
            GnssError::Config {
                field: "gnss.pseudolites_enu_m",
                ..
            }
        ));
        let bad = ClockConfig {
            drift_noise_m_per_s_sqrt_s: -1.0,
            ..ClockConfig::default()
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn config_parses_partial_toml_and_refuses_unknown_keys() {
        let cfg: ConstellationConfig = toml::from_str("preset = \"pseudolites\"").unwrap();
        assert_eq!(cfg.preset, Preset::Pseudolites);
        assert_eq!(cfg.elevation_mask_deg, 10.0);
        assert!(toml::from_str::<ConstellationConfig>("mask = 3").is_err());
        let clk: ClockConfig = toml::from_str("bias0_m = 5.0").unwrap();
        assert_eq!(clk.bias0_m, 5.0);
        assert!(toml::from_str::<ClockConfig>("bias = 5.0").is_err());
    }

    #[test]
    fn clock_drifts_and_walks() {
        let cfg = ClockConfig {
            bias0_m: 10.0,
            drift_m_per_s: 2.0,
            drift_noise_m_per_s_sqrt_s: 0.0,
        };
        let mut rng = rng::seeded(3);
        let mut c = ReceiverClock::new(&cfg, &mut rng);
        for _ in 0..10 {
            c.step(0.5, &mut rng);
        }
        assert!((c.bias_m() - 20.0).abs() < 1e-9);
        let noisy = ClockConfig::default();
        let mut c = ReceiverClock::new(&noisy, &mut rng);
        let d0 = c.drift_m_per_s();
        for _ in 0..100 {
            c.step(0.2, &mut rng);
        }
        assert_ne!(c.drift_m_per_s(), d0);
    }
}
