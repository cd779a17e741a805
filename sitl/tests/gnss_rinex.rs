//! The simulator's receiver positions a real receiver: GEONET station 3040,
//! 2005-04-02 00:00–00:59:30 GPS time, C1 code + broadcast ephemerides
//! (`../shared/data/rinex`, see its README; skipped in one line where absent).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use driftguard_sitl::gnss::rinex::{read_nav_file, read_obs_file};
use driftguard_sitl::gnss::spp::{Spp, SppConfig};
use nalgebra::Vector3;

/// 3-D errors of every epoch against the header position.
fn errors(cfg: SppConfig) -> Vec<f64> {
    let rinex = common::shared_data("rinex").unwrap_or_default();
    let obs = read_obs_file(&rinex.join("30400920.05o")).unwrap();
    let nav = read_nav_file(&rinex.join("30400920.05n")).unwrap();
    let truth = Vector3::new(-3_978_242.434_8, 3_382_841.171_5, 3_649_902.766_7);
    assert_eq!(obs.header.approx_pos_ecef_m, Some(truth));
    let mut spp = Spp::new(&obs, &nav, cfg).unwrap();
    obs.epochs
        .iter()
        .map(|ep| {
            let fix = spp
                .solve_epoch(ep)
                .unwrap_or_else(|e| panic!("{} : {e}", ep.epoch.iso8601()));
            assert!(fix.sats >= 6 && fix.gdop < 5.0, "{fix:?}");
            (fix.pos_ecef_m - truth).norm()
        })
        .collect()
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

#[test]
fn every_epoch_converges_within_metres_of_the_header_position() {
    if common::shared_data("rinex").is_none() {
        return;
    }
    let e = errors(SppConfig::default());
    assert_eq!(e.len(), 120);
    let med = median(&e);
    let max = e.iter().copied().fold(0.0, f64::max);
    eprintln!("median {med:.3} m, max {max:.3} m");
    assert!(med <= 2.0, "median {med}");
    assert!(max <= 6.0, "max {max}");
}

#[test]
fn corrections_matter() {
    if common::shared_data("rinex").is_none() {
        return;
    }
    // Without ionosphere and troposphere the same data lands clearly worse:
    // the corrections are not decoration.
    let full = median(&errors(SppConfig::default()));
    let bare = median(&errors(SppConfig {
        ionosphere: false,
        troposphere: false,
        ..SppConfig::default()
    }));
    eprintln!("median with corrections {full:.3} m, without {bare:.3} m");
    assert!(bare > full + 1.0, "bare {bare} full {full}");
}
