//! Channel conversion: the autopilot's fused estimate from `POS` with EKF velocity and
//! attitude heading, the GNSS fixes joined with their GPA accuracies, and the stable
//! time ordering of a channel with its count of records out of order.

use super::*;
use crate::time::VehicleUs;

/// The `POS` records (in time order) as the autopilot's estimate: velocity from the
/// EKF source with the most samples (ties: [`VELOCITY_SOURCES`] order), heading from
/// the attitude, each the nearest in time within 1 s (module doc).
pub(super) fn fuse_global(
    pos: Vec<PosRaw>,
    velocity: [Vec<VelRaw>; 3],
    attitude: &[AttitudeRecord],
    origin: Option<LogOrigin>,
) -> Vec<GlobalRecord> {
    let mut best: Vec<VelRaw> = Vec::new();
    for v in velocity {
        if v.len() > best.len() {
            best = v;
        }
    }
    best.sort_by_key(|v| v.0);
    pos.into_iter()
        .map(|(time_us, lat_deg, lon_deg, alt_msl_m, rel)| {
            // No velocity within reach: 0, the position is what the record is for.
            let [vn, ve, vd] = nearest(&best, time_us, |v| v.0).map_or([0.0; 3], |v| v.1);
            let heading_deg = nearest(attitude, time_us, |a| a.time_us.as_us())
                .map(|a| a.yaw_rad.to_degrees().rem_euclid(360.0));
            GlobalRecord {
                time_us,
                position: GlobalPosition {
                    time_boot_ms: boot_ms(time_us),
                    lat_deg,
                    lon_deg,
                    alt_msl_m,
                    relative_alt_m: rel
                        .unwrap_or_else(|| origin.map_or(0.0, |o| alt_msl_m - o.alt_msl_m)),
                    vn_m_s: vn,
                    ve_m_s: ve,
                    vd_m_s: vd,
                    heading_deg,
                },
            }
        })
        .collect()
}

/// The GNSS fixes with the accuracies of the GPA record of the same time.
pub(super) fn with_accuracy(mut gnss: Vec<GpsRaw>, mut accuracy: Vec<Accuracy>) -> Vec<GpsRaw> {
    accuracy.sort_by_key(|a| a.0);
    for fix in &mut gnss {
        if let Ok(i) = accuracy.binary_search_by_key(&fix.time_us, |a| VehicleUs::from_us(a.0))
            && let Some((_, [h, v, s])) = accuracy.get(i)
        {
            fix.h_acc_m = *h;
            fix.v_acc_m = *v;
            fix.vel_acc_m_s = *s;
        }
    }
    gnss
}

/// The records in file order less those with time 0, going backwards, or (when
/// `check_jumps`) a lone jump ahead that the next record contradicts; each dropped
/// one counted in `bad`. The result is stably sorted by time.
pub(super) fn in_time_order<T>(
    items: Vec<T>,
    time: impl Fn(&T) -> u64,
    check_jumps: bool,
    bad: &mut u64,
) -> Vec<T> {
    let times: Vec<u64> = items.iter().map(&time).collect();
    let mut out = Vec::with_capacity(items.len());
    let mut last: Option<u64> = None;
    for (i, item) in items.into_iter().enumerate() {
        let t = times.get(i).copied().unwrap_or(0);
        let next = times.get(i + 1).copied();
        let lone_jump = check_jumps
            && last.is_some_and(|l| t.saturating_sub(l) > TIME_JUMP_CHECK_US)
            && next.is_some_and(|n| n < t);
        if t == 0 || last.is_some_and(|l| t < l) || lone_jump {
            *bad += 1;
            continue;
        }
        last = Some(t);
        out.push(item);
    }
    out.sort_by_key(|r| time(r));
    out
}
