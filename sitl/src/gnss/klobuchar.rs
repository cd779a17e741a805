//! Atmospheric delays for the real-data path: the Klobuchar ionosphere
//! (IS-GPS-200 §20.3.3.5.2.5, coefficients from the navigation header's
//! `ION ALPHA`/`ION BETA`) and the Saastamoinen troposphere with a standard
//! atmosphere (Saastamoinen 1972; pressure from the ICAO standard atmosphere,
//! 70 % relative humidity).
//!
//! Invariants: both return delays in metres on L1, finite and ≥ 0 for any
//! elevation in (0, π/2]; the Klobuchar night-time floor is 5 ns.

use super::SPEED_OF_LIGHT_M_S;
use super::rinex::IonoCoefficients;

/// Klobuchar L1 ionospheric delay, metres.
///
/// `lat_rad`, `lon_rad`: receiver geodetic position; `el_rad`, `az_rad`:
/// satellite elevation and azimuth; `t_gps_s`: GPS time (any epoch; only the
/// time of day matters).
pub fn klobuchar_m(
    iono: &IonoCoefficients,
    lat_rad: f64,
    lon_rad: f64,
    el_rad: f64,
    az_rad: f64,
    t_gps_s: f64,
) -> f64 {
    use std::f64::consts::PI;
    // Work in semicircles as the ICD does.
    let phi_u = lat_rad / PI;
    let lambda_u = lon_rad / PI;
    let e = el_rad / PI;
    // Earth-centred angle to the ionospheric pierce point.
    let psi = 0.0137 / (e + 0.11) - 0.022;
    let phi_i = (phi_u + psi * az_rad.cos()).clamp(-0.416, 0.416);
    let lambda_i = lambda_u + psi * az_rad.sin() / (phi_i * PI).cos();
    // Geomagnetic latitude of the pierce point.
    let phi_m = phi_i + 0.064 * ((lambda_i - 1.617) * PI).cos();
    let t = (4.32e4 * lambda_i + t_gps_s).rem_euclid(86_400.0);
    let poly = |c: &[f64; 4]| c[0] + phi_m * (c[1] + phi_m * (c[2] + phi_m * c[3]));
    let amp = poly(&iono.alpha).max(0.0);
    let per = poly(&iono.beta).max(72_000.0);
    let x = 2.0 * PI * (t - 50_400.0) / per;
    let f = 1.0 + 16.0 * (0.53 - e).powi(3);
    let delay_s = if x.abs() < 1.57 {
        f * (5e-9 + amp * (1.0 - x * x / 2.0 + x.powi(4) / 24.0))
    } else {
        f * 5e-9
    };
    delay_s * SPEED_OF_LIGHT_M_S
}

/// Saastamoinen tropospheric delay (hydrostatic + wet), metres, with a
/// standard atmosphere at height `h_m` (clamped to 0..10 km) and 70 %
/// humidity; `lat_rad` geodetic latitude, `el_rad` elevation.
pub fn saastamoinen_m(lat_rad: f64, h_m: f64, el_rad: f64) -> f64 {
    let h = h_m.clamp(0.0, 10_000.0);
    let el = el_rad.max(1e-3);
    // Standard atmosphere: pressure hPa, temperature K, water vapour hPa.
    let p_hpa = 1013.25 * (1.0 - 2.2557e-5 * h).powf(5.2568);
    let t_k = 15.0 - 6.5e-3 * h + 273.16;
    let humidity = 0.7;
    let e_hpa = 6.108 * humidity * ((17.15 * t_k - 4684.0) / (t_k - 38.45)).exp();
    let cos_z = el.sin(); // cos of the zenith angle
    let hydro =
        0.002_276_8 * p_hpa / (1.0 - 0.002_66 * (2.0 * lat_rad).cos() - 0.000_28 * h / 1e3) / cos_z;
    let wet = 0.002_277 * (1255.0 / t_k + 0.05) * e_hpa / cos_z;
    hydro + wet
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn troposphere_is_about_2_4_m_at_zenith_and_grows_with_slant() {
        let z = saastamoinen_m(0.7, 0.0, std::f64::consts::FRAC_PI_2);
        assert!((2.2..2.7).contains(&z), "{z}");
        let low = saastamoinen_m(0.7, 0.0, 10f64.to_radians());
        assert!((low / z - 1.0 / 10f64.to_radians().sin()).abs() < 0.01);
    }

    #[test]
    fn klobuchar_night_floor_and_day_bulge() {
        let iono = IonoCoefficients {
            alpha: [1.118e-8, 1.49e-8, -5.96e-8, -5.96e-8],
            beta: [8.806e4, 1.638e4, -1.966e5, -1.311e5],
        };
        let zen = std::f64::consts::FRAC_PI_2;
        // Local midnight at longitude 0: the 5 ns floor times the obliquity.
        let night = klobuchar_m(&iono, 0.6, 0.0, zen, 0.0, 0.0);
        let f = 1.0 + 16.0 * (0.53f64 - 0.5).powi(3);
        assert!(
            (night - f * 5e-9 * SPEED_OF_LIGHT_M_S).abs() < 1e-9,
            "{night}"
        );
        // Local 14:00: larger.
        let day = klobuchar_m(&iono, 0.6, 0.0, zen, 0.0, 50_400.0);
        assert!(day > night * 1.5, "day {day} night {night}");
    }
}
