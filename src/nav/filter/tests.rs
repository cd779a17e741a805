//! The expanded Joseph update against the dense form.

use super::update::select;
use super::*;
use crate::nav::sim::{self, FlightCfg};
use crate::nav::tests as nav_tests;
use nalgebra::{SMatrix, SVector};

/// The expanded Joseph update of [`NavFilter::kalman_update`] against the
/// dense (I − KH) P (I − KH)ᵀ + K R Kᵀ, on the correlated P of a seeded
/// flight (60 s aided, GNSS with velocity), for the 3-, 2- and 6-dof
/// updates, with the sensor errors free and frozen: P and δx agree to
/// round-off (relative 1e-10 of the largest entry).
#[test]
fn expanded_joseph_equals_the_dense_form() {
    let mut cfg = FlightCfg::nominal(300);
    cfg.gnss_vel_m_s = Some(0.1);
    cfg.attitude_sigma_deg = (0.1, 1.0);
    let fl = sim::flight(5, &cfg);
    let mut f = NavFilter::new(NavConfig::default()).unwrap();
    nav_tests::init(&mut f, &fl);
    nav_tests::run(&mut f, &fl, true, true, |_, _, _| {});
    fn dense<const M: usize>(
        f: &NavFilter,
        first: usize,
        nu: &SVector<f64, M>,
        r: &SVector<f64, M>,
    ) -> (SVector<f64, N_ERR>, Cov) {
        let p = f.x.cov;
        let h = select::<M>(first);
        let rm = SMatrix::<f64, M, M>::from_diagonal(r);
        let s = h * p * h.transpose() + rm;
        let mut k = p * h.transpose() * s.try_inverse().unwrap();
        if f.accel_bias_frozen {
            k.fixed_rows_mut::<3>(IB).fill(0.0);
            k.fixed_rows_mut::<3>(IE).fill(0.0);
        }
        let ikh = Cov::identity() - k * h;
        (k * nu, ikh * p * ikh.transpose() + k * rm * k.transpose())
    }
    fn check(a: &NavFilter, b: &NavFilter, dx: &SVector<f64, N_ERR>, pn: &Cov, what: &str) {
        let scale = pn.amax();
        let dp = (b.x.cov - pn).amax();
        assert!(dp <= 1e-10 * scale, "{what}: P off by {dp} (scale {scale})");
        let moved = (b.x.pos_enu_m - a.x.pos_enu_m) - dx.fixed_rows::<3>(IP);
        let biased = (b.x.accel_bias_enu_m_s2 - a.x.accel_bias_enu_m_s2) - dx.fixed_rows::<3>(IB);
        let tilted = (b.x.attitude_error_rad - a.x.attitude_error_rad) - dx.fixed_rows::<3>(IE);
        for e in [moved, biased, tilted] {
            assert!(
                e.amax() <= 1e-10 * dx.amax().max(1e-12),
                "{what}: δx off by {}",
                e.amax()
            );
        }
    }
    for frozen in [false, true] {
        f.set_accel_bias_frozen(frozen);
        let nu3 = SVector::<f64, 3>::new(1.5, -0.7, 2.0);
        let r3 = SVector::<f64, 3>::new(1.0, 1.0, 16.0);
        let (dx, pn) = dense::<3>(&f, IP, &nu3, &r3);
        let mut g = f.clone();
        g.kalman_update::<3>(IP, &nu3, &r3).unwrap();
        check(&f, &g, &dx, &pn, "3 dof");
        let nu2 = SVector::<f64, 2>::new(0.2, -0.1);
        let r2 = SVector::<f64, 2>::new(0.01, 0.01);
        let (dx, pn) = dense::<2>(&f, IV, &nu2, &r2);
        let mut g = f.clone();
        g.kalman_update::<2>(IV, &nu2, &r2).unwrap();
        check(&f, &g, &dx, &pn, "2 dof");
        let nu6 = SVector::<f64, 6>::from([1.0, -1.0, 0.5, 0.1, 0.2, -0.1]);
        let r6 = SVector::<f64, 6>::from([1.0, 1.0, 16.0, 0.01, 0.01, 0.01]);
        let (dx, pn) = dense::<6>(&f, IP, &nu6, &r6);
        let mut g = f.clone();
        g.kalman_update::<6>(IP, &nu6, &r6).unwrap();
        check(&f, &g, &dx, &pn, "6 dof");
    }
}
