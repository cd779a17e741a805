//! The pseudolite preset: every transmitter visible across the default arena,
//! usable vertical geometry, and the receiver recovers positions there.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use driftguard_sitl::geo::{Geodetic, LocalFrame};
use driftguard_sitl::gnss::{
    Constellation, ConstellationConfig, DEFAULT_PSEUDOLITES_ENU_M, Preset, Receiver, pseudoranges,
};
use driftguard_sitl::rng;
use nalgebra::Vector3;

#[test]
fn pseudolites_cover_the_arena_with_usable_dop() {
    let frame = LocalFrame::new(Geodetic::from_deg(52.07, -0.63, 110.0));
    let cfg = ConstellationConfig {
        preset: Preset::Pseudolites,
        ..ConstellationConfig::default()
    };
    let sky = Constellation::new(&cfg, &frame, &mut rng::seeded(1)).unwrap();
    let (mut sats, mut meas) = (Vec::new(), Vec::new());
    let mut worst = (0.0f64, 0.0f64);
    for e in [-60.0, 120.0, 300.0] {
        for n in [-60.0, 120.0, 300.0] {
            for u in [0.0, 60.0, 120.0] {
                let truth = frame.enu_to_ecef(&Vector3::new(e, n, u));
                sky.visible(0.0, &truth, &mut sats);
                assert_eq!(sats.len(), DEFAULT_PSEUDOLITES_ENU_M.len());
                pseudoranges(&truth, 500.0, &sats, 0.0, &mut rng::seeded(2), &mut meas);
                // Cold start: from the Earth's centre the geometry is
                // degenerate, so the receiver falls back to the centroid.
                let fix = Receiver::new(1.0).solve(&meas).unwrap();
                assert!((fix.pos_ecef_m - truth).norm() < 1e-6, "at {e} {n} {u}");
                worst = (worst.0.max(fix.hdop), worst.1.max(fix.vdop));
            }
        }
    }
    eprintln!("worst HDOP {:.2} VDOP {:.2}", worst.0, worst.1);
    assert!(worst.0 < 2.0 && worst.1 < 4.0, "{worst:?}");
}
