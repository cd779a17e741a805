//! Frames: WGS84 geodetic, ECEF and the local ENU frame about a home origin.
//!
//! The world works in local ENU metres about `home`; the GNSS code works in
//! ECEF metres; MAVLink speaks WGS84 (degE7, mm). Conversions live here and
//! nowhere else: the exact ones ([`Geodetic`], [`LocalFrame`]) and the tangent-plane
//! offsets the companion's ExternalNav records and the flight-log tools use
//! ([`offset_lat_lon_deg`], [`north_east_m`]), all on the one set of constants. Constants from NIMA TR8350.2 (WGS84).

use nalgebra::{Matrix3, Vector3};

/// WGS84 semi-major axis, metres.
pub const WGS84_A_M: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// First eccentricity squared.
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// A geodetic position: latitude and longitude in radians, height above the
/// ellipsoid in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geodetic {
    pub lat_rad: f64,
    pub lon_rad: f64,
    pub alt_m: f64,
}

impl Geodetic {
    /// From degrees and metres.
    pub fn from_deg(lat_deg: f64, lon_deg: f64, alt_m: f64) -> Self {
        Self {
            lat_rad: lat_deg.to_radians(),
            lon_rad: lon_deg.to_radians(),
            alt_m,
        }
    }

    /// ECEF position, metres.
    pub fn to_ecef(&self) -> Vector3<f64> {
        let (sl, cl) = self.lat_rad.sin_cos();
        let (so, co) = self.lon_rad.sin_cos();
        let n = WGS84_A_M / (1.0 - WGS84_E2 * sl * sl).sqrt();
        Vector3::new(
            (n + self.alt_m) * cl * co,
            (n + self.alt_m) * cl * so,
            (n * (1.0 - WGS84_E2) + self.alt_m) * sl,
        )
    }

    /// Geodetic from ECEF (Bowring's iteration, converged to < 1e-12 rad).
    pub fn from_ecef(p: &Vector3<f64>) -> Self {
        let lon = p.y.atan2(p.x);
        let r = (p.x * p.x + p.y * p.y).sqrt();
        let mut lat = p.z.atan2(r * (1.0 - WGS84_E2));
        let mut alt = 0.0;
        for _ in 0..10 {
            let sl = lat.sin();
            let n = WGS84_A_M / (1.0 - WGS84_E2 * sl * sl).sqrt();
            alt = if lat.cos().abs() > 1e-9 {
                r / lat.cos() - n
            } else {
                p.z.abs() - n * (1.0 - WGS84_E2)
            };
            let next = p.z.atan2(r * (1.0 - WGS84_E2 * n / (n + alt)));
            let done = (next - lat).abs() < 1e-12;
            lat = next;
            if done {
                break;
            }
        }
        Self {
            lat_rad: lat,
            lon_rad: lon,
            alt_m: alt,
        }
    }
}

/// The local East-North-Up frame about a home point.
#[derive(Debug, Clone, Copy)]
pub struct LocalFrame {
    pub home: Geodetic,
    home_ecef: Vector3<f64>,
    /// Rows are the E, N, U unit vectors in ECEF.
    ecef_to_enu: Matrix3<f64>,
}

impl LocalFrame {
    /// The frame about `home`.
    pub fn new(home: Geodetic) -> Self {
        let (sl, cl) = home.lat_rad.sin_cos();
        let (so, co) = home.lon_rad.sin_cos();
        let ecef_to_enu = Matrix3::new(
            -so,
            co,
            0.0, //
            -sl * co,
            -sl * so,
            cl, //
            cl * co,
            cl * so,
            sl,
        );
        Self {
            home,
            home_ecef: home.to_ecef(),
            ecef_to_enu,
        }
    }

    /// Home in ECEF, metres.
    pub fn home_ecef(&self) -> Vector3<f64> {
        self.home_ecef
    }

    /// ENU metres → ECEF metres.
    pub fn enu_to_ecef(&self, enu: &Vector3<f64>) -> Vector3<f64> {
        self.home_ecef + self.ecef_to_enu.transpose() * enu
    }

    /// ECEF metres → ENU metres.
    pub fn ecef_to_enu(&self, ecef: &Vector3<f64>) -> Vector3<f64> {
        self.ecef_to_enu * (ecef - self.home_ecef)
    }

    /// Rotate an ECEF direction/velocity into ENU (no translation).
    pub fn rotate_to_enu(&self, v_ecef: &Vector3<f64>) -> Vector3<f64> {
        self.ecef_to_enu * v_ecef
    }

    /// Rotate an ENU direction/velocity into ECEF (no translation).
    pub fn rotate_to_ecef(&self, v_enu: &Vector3<f64>) -> Vector3<f64> {
        self.ecef_to_enu.transpose() * v_enu
    }

    /// ENU metres → geodetic.
    pub fn enu_to_geodetic(&self, enu: &Vector3<f64>) -> Geodetic {
        Geodetic::from_ecef(&self.enu_to_ecef(enu))
    }

    /// Geodetic → ENU metres.
    pub fn geodetic_to_enu(&self, g: &Geodetic) -> Vector3<f64> {
        self.ecef_to_enu(&g.to_ecef())
    }
}

/// The WGS-84 radii of curvature at geodetic latitude `lat_rad`: the meridian radius
/// M = a(1 − e²)/W³ and the prime-vertical radius N = a/W, W = √(1 − e² sin²φ),
/// metres (Groves §2.4.2).
fn radii_of_curvature_m(lat_rad: f64) -> (f64, f64) {
    let s2 = lat_rad.sin().powi(2);
    let w = (1.0 - WGS84_E2 * s2).sqrt();
    let m = WGS84_A_M * (1.0 - WGS84_E2) / (w * w * w);
    let n = WGS84_A_M / w;
    (m, n)
}

/// The latitude and longitude (degrees) `north_m`, `east_m` from (`lat_deg`,
/// `lon_deg`) on the local tangent plane, with the radii of curvature at `lat_deg`
/// (meridian M, prime vertical N): Δφ = n/M, Δλ = e/(N cos φ). Good to centimetres
/// over the few kilometres a companion's estimate is from home; [`LocalFrame`] is the
/// exact conversion.
#[must_use]
pub fn offset_lat_lon_deg(lat_deg: f64, lon_deg: f64, north_m: f64, east_m: f64) -> (f64, f64) {
    let phi = lat_deg.to_radians();
    let (m, n) = radii_of_curvature_m(phi);
    let dlat = north_m / m;
    let dlon = east_m / (n * phi.cos().max(1e-9));
    (lat_deg + dlat.to_degrees(), lon_deg + dlon.to_degrees())
}

/// The north and east metres of (`lat_deg`, `lon_deg`) from (`lat0_deg`, `lon0_deg`)
/// on the tangent plane at the latter (the inverse of [`offset_lat_lon_deg`], with
/// the same radii of curvature).
#[must_use]
pub fn north_east_m(lat0_deg: f64, lon0_deg: f64, lat_deg: f64, lon_deg: f64) -> (f64, f64) {
    let phi = lat0_deg.to_radians();
    let (m, n) = radii_of_curvature_m(phi);
    (
        (lat_deg - lat0_deg).to_radians() * m,
        (lon_deg - lon0_deg).to_radians() * n * phi.cos(),
    )
}

/// ENU ↔ NED: the horizontal axes swapped, the vertical negated — its own inverse.
/// The one conversion between the frames: the world's sensors, the companion's
/// filter and the link's ExternalNav records all use it.
#[must_use]
pub fn enu_ned(v: [f64; 3]) -> [f64; 3] {
    [v[1], v[0], -v[2]]
}

/// [`enu_ned`] on a vector.
#[must_use]
pub fn enu_ned_vec(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::from(enu_ned([v.x, v.y, v.z]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ecef_round_trip() {
        let g = Geodetic::from_deg(52.07, -0.63, 110.0);
        let back = Geodetic::from_ecef(&g.to_ecef());
        assert!((back.lat_rad - g.lat_rad).abs() < 1e-11);
        assert!((back.lon_rad - g.lon_rad).abs() < 1e-11);
        assert!((back.alt_m - g.alt_m).abs() < 1e-4);
    }

    #[test]
    fn enu_round_trip_and_up_is_up() {
        let f = LocalFrame::new(Geodetic::from_deg(52.07, -0.63, 110.0));
        let p = Vector3::new(12.0, -7.5, 30.0);
        let back = f.ecef_to_enu(&f.enu_to_ecef(&p));
        assert!((back - p).norm() < 1e-6);
        let up = f.enu_to_geodetic(&Vector3::new(0.0, 0.0, 10.0));
        assert!((up.alt_m - 120.0).abs() < 1e-4);
    }

    #[test]
    fn tangent_plane_offsets_invert_and_agree_with_the_exact_frame() {
        let (lat0, lon0) = (52.07, -0.63);
        let (lat, lon) = offset_lat_lon_deg(lat0, lon0, 300.0, -450.0);
        let (n, e) = north_east_m(lat0, lon0, lat, lon);
        assert!(
            (n - 300.0).abs() < 1e-9 && (e + 450.0).abs() < 1e-9,
            "{n} {e}"
        );
        let f = LocalFrame::new(Geodetic::from_deg(lat0, lon0, 0.0));
        let enu = f.geodetic_to_enu(&Geodetic::from_deg(lat, lon, 0.0));
        // the tangent plane against the exact frame: centimetres at half a kilometre
        assert!(
            (enu.x + 450.0).abs() < 0.05 && (enu.y - 300.0).abs() < 0.05,
            "{enu}"
        );
    }
}
