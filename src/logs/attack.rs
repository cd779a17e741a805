//! Attacks written into a recorded flight: the SITL spoofer's one definition of each
//! attack ([`driftguard_sitl::gnss::spoofer::Spoofer`]) applied to a log's GNSS fixes
//! from a chosen time, position, velocity and altitude consistently, as a spoofer
//! that fakes a whole receiver solution would.
//!
//! The log's own fix is the spoofer's "truth" (it is what the receiver reported
//! before the attack; its own noise stays in). For every fix, in a local ENU frame at
//! home ([`ImportedLog::home`]):
//!
//! - the step is the time since the first fix over the spoofer's tick
//!   ([`ATTACK_TICK_S`], 0.2 s: the paper's schedule counts steps), the onset step is
//!   the chosen onset's, and the spoofer observes every fix ([`Spoofer::observe`]);
//! - the position becomes [`Spoofer::spoofed_enu_m`]'s, written back as latitude,
//!   longitude and altitude;
//! - the velocity (ground speed and course; a log's fix has no vertical speed here)
//!   becomes [`Spoofer::spoofed_velocity_enu`]'s horizontal part: the Doppler of a
//!   consistent spoofer is the derivative of the position it fakes.
//!
//! - the autopilot's fused estimate (the log's `global`, GLOBAL_POSITION_INT) follows
//!   the attacked fixes: an EKF fusing a consistent spoofer's fixes is dragged with them.
//!
//! What a position-domain log cannot carry is refused by name: `partial` (an
//! inconsistent subset of pseudoranges has no single position), and `time-push`
//! moves the receiver's clock, not its position (the fixes come out unchanged, which
//! [`inject`] says). The IMU, attitude and barometer are never touched: they are what
//! a spoofer cannot fake.

use crate::time::VehicleUs;
use driftguard_sitl::geo::{Geodetic, LocalFrame};
use driftguard_sitl::gnss::spoofer::{AttackKind, AttackParams, SpoofContext, Spoofer};
use nalgebra::Vector3;

use super::ImportedLog;

/// The spoofer's tick in a log, s (the steps of [`AttackParams`] count it).
pub const ATTACK_TICK_S: f64 = 0.2;

/// An attack to write into a log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogAttack {
    /// Which attack.
    pub kind: AttackKind,
    /// The onset, s after the log's first 3-D fix.
    pub onset_after_first_fix_s: f64,
    /// The attack's parameters (the onset step is set from the onset above).
    pub params: AttackParams,
}

/// Why an attack cannot be written into a log.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AttackError {
    /// The attack needs pseudoranges.
    #[error("{0}: an attack on a subset of pseudoranges has no position to write into a log")]
    NeedsRanges(&'static str),
    /// The log has no 3-D fix (no home, no onset).
    #[error("the log has no 3-D GNSS fix to attack")]
    NoFix,
    /// A parameter is out of range.
    #[error(transparent)]
    Param(#[from] driftguard_sitl::gnss::spoofer::AttackParamError),
    /// The log's fixes end before the onset.
    #[error("the log's 3-D fixes end {0:.1} s after the first, before the onset")]
    EndsBeforeOnset(f64),
    /// The onset is not a finite time ≥ 0.
    #[error("onset {0} s: must be a finite time ≥ 0 after the first 3-D fix")]
    Onset(f64),
}

/// What [`inject`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Injected {
    /// The onset, µs on the log's clock.
    pub onset_us: u64,
    /// Fixes rewritten.
    pub fixes_changed: usize,
    /// The largest horizontal offset written, m.
    pub max_offset_m: f64,
}

/// The log's first 3-D fix time, µs.
#[must_use]
pub fn first_fix_us(log: &ImportedLog) -> Option<u64> {
    log.gnss
        .iter()
        .find(|f| f.fix_type.is_3d())
        .map(|f| f.time_us.as_us())
}

/// Write `attack` into `log`'s GNSS fixes (see the module doc).
///
/// # Errors
/// [`AttackError`] naming what the log or the attack lacks.
pub fn inject(log: &mut ImportedLog, attack: &LogAttack) -> Result<Injected, AttackError> {
    if attack.kind == AttackKind::Partial {
        return Err(AttackError::NeedsRanges(attack.kind.name()));
    }
    if !(attack.onset_after_first_fix_s.is_finite() && attack.onset_after_first_fix_s >= 0.0) {
        return Err(AttackError::Onset(attack.onset_after_first_fix_s));
    }
    let (Some(t0_us), Some((_, home))) = (first_fix_us(log), log.home()) else {
        return Err(AttackError::NoFix);
    };
    let onset_step = (attack.onset_after_first_fix_s / ATTACK_TICK_S).round() as u32;
    let params = AttackParams {
        onset_step,
        end_step: attack.params.end_step.map(|e| e.max(onset_step + 1)),
        ..attack.params.clone()
    };
    params.validate()?;
    let frame = LocalFrame::new(Geodetic::from_deg(
        home.lat_deg,
        home.lon_deg,
        home.alt_msl_m,
    ));
    let mut spoofer = Spoofer::new(attack.kind, &params, &frame);
    let onset_us = t0_us + (f64::from(onset_step) * ATTACK_TICK_S * 1e6).round() as u64;
    let last_us = log
        .gnss
        .iter()
        .rev()
        .find(|f| f.fix_type.is_3d())
        .map_or(t0_us, |f| f.time_us.as_us());
    if last_us < onset_us {
        return Err(AttackError::EndsBeforeOnset(
            last_us.saturating_sub(t0_us) as f64 * 1e-6,
        ));
    }
    let mut out = Injected {
        onset_us,
        fixes_changed: 0,
        max_offset_m: 0.0,
    };
    // Each attacked fix's time, position offset and velocity change (ENU), for the
    // autopilot's fused estimate below.
    let mut moved: Vec<(u64, Vector3<f64>, Vector3<f64>)> = Vec::new();
    for fix in log
        .gnss
        .iter_mut()
        .filter(|f| f.time_us >= VehicleUs::from_us(t0_us))
    {
        let t_s = fix.time_us.as_us().saturating_sub(t0_us) as f64 * 1e-6;
        let truth =
            frame.geodetic_to_enu(&Geodetic::from_deg(fix.lat_deg, fix.lon_deg, fix.alt_msl_m));
        let ctx = SpoofContext {
            // The tick a fix falls in (a nudge for stamps on the tick's grid, whose
            // µs → s conversion may fall a hair short of it).
            step: (t_s / ATTACK_TICK_S + 1e-6).floor() as u32,
            t_s,
            truth_enu_m: truth,
            clock_bias_m: 0.0,
            sigma_m: 0.0,
        };
        if !spoofer.observe(&ctx) || !fix.fix_type.is_3d() {
            continue;
        }
        let (p, _clock_m) = spoofer.spoofed_enu_m(&ctx);
        let g = frame.enu_to_geodetic(&p);
        fix.lat_deg = g.lat_rad.to_degrees();
        fix.lon_deg = g.lon_rad.to_degrees();
        fix.alt_msl_m = g.alt_m;
        let mut dv = Vector3::zeros();
        if let (Some(gs), Some(cog)) = (fix.ground_speed_m_s, fix.course_deg) {
            let c = cog.to_radians();
            let v = Vector3::new(gs * c.sin(), gs * c.cos(), 0.0);
            let (vs, _) = spoofer.spoofed_velocity_enu(&ctx, &v, ATTACK_TICK_S);
            fix.ground_speed_m_s = Some(vs.x.hypot(vs.y));
            fix.course_deg = Some(vs.x.atan2(vs.y).to_degrees().rem_euclid(360.0));
            dv = Vector3::new(vs.x - v.x, vs.y - v.y, 0.0);
        }
        let d = p - truth;
        moved.push((fix.time_us.as_us(), d, dv));
        out.max_offset_m = out.max_offset_m.max(d.x.hypot(d.y));
        if d.norm() > 0.0 {
            out.fixes_changed += 1;
        }
    }
    follow_the_fixes(log, &frame, &moved);
    Ok(out)
}

/// The autopilot's fused estimate (GLOBAL_POSITION_INT) under the attack: an EKF that
/// fuses the spoofed fixes follows them, so each estimate takes the offset and the
/// velocity change of the latest attacked fix at or before it (a spoofer that drags
/// slowly is followed by the EKF; its innovation gate is what a jump may trip, which
/// this does not model). Before the first attacked fix nothing changes.
fn follow_the_fixes(
    log: &mut ImportedLog,
    frame: &LocalFrame,
    moved: &[(u64, Vector3<f64>, Vector3<f64>)],
) {
    for g in &mut log.global {
        let k = moved.partition_point(|(t, _, _)| *t <= g.time_us);
        let Some((_, d, dv)) = k.checked_sub(1).and_then(|k| moved.get(k)) else {
            continue;
        };
        if d.norm() == 0.0 && dv.norm() == 0.0 {
            continue;
        }
        let p = &mut g.position;
        let enu = frame.geodetic_to_enu(&Geodetic::from_deg(p.lat_deg, p.lon_deg, p.alt_msl_m));
        let moved_to = frame.enu_to_geodetic(&(enu + d));
        p.lat_deg = moved_to.lat_rad.to_degrees();
        p.lon_deg = moved_to.lon_rad.to_degrees();
        p.alt_msl_m = moved_to.alt_m;
        p.relative_alt_m += d.z;
        p.vn_m_s += dv.y;
        p.ve_m_s += dv.x;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::vocab::{FixType, GpsRaw};
    use crate::logs::{Autopilot, ImportCounts, LogFormat};

    /// A log of fixes every 0.2 s flying north at 2 m/s from (43°, −2°, 100 m).
    fn log() -> ImportedLog {
        let frame = LocalFrame::new(Geodetic::from_deg(43.0, -2.0, 100.0));
        let gnss: Vec<GpsRaw> = (0..600u64)
            .map(|k| {
                let t_s = k as f64 * 0.2;
                let g = frame.enu_to_geodetic(&Vector3::new(0.0, 2.0 * t_s, 0.0));
                let mut f = GpsRaw::position(
                    VehicleUs::from_us(1_000_000 + k * 200_000),
                    g.lat_rad.to_degrees(),
                    g.lon_rad.to_degrees(),
                    g.alt_m,
                    FixType::Fix3d,
                    Some(9),
                );
                f.ground_speed_m_s = Some(2.0);
                f.course_deg = Some(0.0);
                f
            })
            .collect();
        let global = gnss_global(&gnss);
        ImportedLog {
            format: LogFormat::DataFlash,
            autopilot: Autopilot::ArduPilot,
            firmware: None,
            imu: Vec::new(),
            gnss,
            attitude: Vec::new(),
            baro: Vec::new(),
            global,
            modes: Vec::new(),
            armed: Vec::new(),
            origin: None,
            counts: ImportCounts::default(),
        }
    }

    /// The autopilot's estimate at every fix: the fix itself, flying north at 2 m/s.
    fn gnss_global(gnss: &[GpsRaw]) -> Vec<crate::logs::GlobalRecord> {
        gnss.iter()
            .map(|f| crate::logs::GlobalRecord {
                time_us: f.time_us.as_us(),
                position: crate::link::vocab::GlobalPosition {
                    time_boot_ms: crate::logs::boot_ms(f.time_us.as_us()),
                    lat_deg: f.lat_deg,
                    lon_deg: f.lon_deg,
                    alt_msl_m: f.alt_msl_m,
                    relative_alt_m: 0.0,
                    vn_m_s: 2.0,
                    ve_m_s: 0.0,
                    vd_m_s: 0.0,
                    heading_deg: Some(0.0),
                },
            })
            .collect()
    }

    fn offsets(before: &ImportedLog, after: &ImportedLog) -> Vec<(f64, Vector3<f64>)> {
        let f0 = &before.gnss[0];
        let frame = LocalFrame::new(Geodetic::from_deg(f0.lat_deg, f0.lon_deg, f0.alt_msl_m));
        let enu = |f: &GpsRaw| {
            frame.geodetic_to_enu(&Geodetic::from_deg(f.lat_deg, f.lon_deg, f.alt_msl_m))
        };
        before
            .gnss
            .iter()
            .zip(&after.gnss)
            .map(|(a, b)| {
                (
                    a.time_us.saturating_sub(f0.time_us) as f64 * 1e-6,
                    enu(b) - enu(a),
                )
            })
            .collect()
    }

    fn attacked(kind: AttackKind, params: AttackParams) -> (ImportedLog, ImportedLog, Injected) {
        let before = log();
        let mut after = before.clone();
        let done = inject(
            &mut after,
            &LogAttack {
                kind,
                onset_after_first_fix_s: 45.0,
                params,
            },
        )
        .unwrap();
        (before, after, done)
    }

    #[test]
    fn a_const_velocity_drag_moves_the_fix_at_its_velocity_from_the_onset() {
        let v = [2.0, 0.0, 0.0];
        let (before, after, done) = attacked(
            AttackKind::ConstVelocity,
            AttackParams {
                velocity_enu_m_s: v,
                ..AttackParams::default()
            },
        );
        assert_eq!(done.onset_us, 1_000_000 + 45_000_000);
        for (t, d) in offsets(&before, &after) {
            let want = if t < 45.0 { 0.0 } else { 2.0 * (t - 45.0) };
            assert!(
                (d.x - want).abs() < 1e-3 && d.y.abs() < 1e-3,
                "t {t}: {d:?}"
            );
        }
        // The autopilot's fused estimate is dragged with the fixes.
        let g = after.global.last().unwrap();
        let g0 = before.global.last().unwrap();
        let (n, e) = crate::link::vocab::north_east_m(
            g0.position.lat_deg,
            g0.position.lon_deg,
            g.position.lat_deg,
            g.position.lon_deg,
        );
        assert!(
            (e - 2.0 * (119.8 - 45.0)).abs() < 0.5 && n.abs() < 0.5,
            "{e} {n}"
        );
        assert!((g.position.ve_m_s - 2.0).abs() < 1e-9);
        assert_eq!(before.global[0], after.global[0]);
        // The velocity is the drag's: 2 m/s east on top of 2 m/s north.
        let f = after.gnss.last().unwrap();
        assert!((f.ground_speed_m_s.unwrap() - 8f64.sqrt()).abs() < 1e-9);
        assert!((f.course_deg.unwrap() - 45.0).abs() < 1e-9);
        assert!((done.max_offset_m - 2.0 * (119.8 - 45.0)).abs() < 1e-2);
    }

    #[test]
    fn ramp_jump_altitude_and_drift_follow_the_spoofers_closed_forms() {
        let (b, a, _) = attacked(
            AttackKind::Ramp,
            AttackParams {
                ramp_accel_m_s2: 0.1,
                velocity_enu_m_s: [0.0, -1.0, 0.0],
                ..AttackParams::default()
            },
        );
        for (t, d) in offsets(&b, &a) {
            let want = if t < 45.0 {
                0.0
            } else {
                -0.05 * (t - 45.0).powi(2)
            };
            assert!((d.y - want).abs() < 1e-3, "ramp t {t}: {d:?}");
        }
        let (b, a, _) = attacked(
            AttackKind::Jump,
            AttackParams {
                jump_offset_enu_m: [50.0, 0.0, 0.0],
                ..AttackParams::default()
            },
        );
        for (t, d) in offsets(&b, &a) {
            let want = if t < 45.0 { 0.0 } else { 50.0 };
            assert!((d.x - want).abs() < 1e-3, "jump t {t}: {d:?}");
        }
        let (b, a, _) = attacked(AttackKind::Altitude, AttackParams::default());
        for (t, d) in offsets(&b, &a) {
            let alpha = (((t / 0.2 + 1e-6).floor() - 225.0) / 50.0).clamp(0.0, 1.0);
            assert!((d.z - 30.0 * alpha).abs() < 1e-4, "altitude t {t}: {d:?}");
            assert!(d.x.hypot(d.y) < 1e-3);
        }
        // The paper's drift towards the origin (home): α·(P_tar − P).
        let (b, a, _) = attacked(AttackKind::Drift, AttackParams::default());
        let frame = LocalFrame::new(Geodetic::from_deg(43.0, -2.0, 100.0));
        for ((t, d), f) in offsets(&b, &a).into_iter().zip(&b.gnss) {
            let p = frame.geodetic_to_enu(&Geodetic::from_deg(f.lat_deg, f.lon_deg, f.alt_msl_m));
            let alpha = (((t / 0.2 + 1e-6).floor() - 225.0) / 50.0).clamp(0.0, 1.0);
            let want = -alpha * p;
            assert!((d - want).norm() < 1e-3, "drift t {t}: {d:?} vs {want:?}");
        }
    }

    #[test]
    fn partial_and_a_log_without_fixes_are_refused_by_name() {
        let mut l = log();
        let e = inject(
            &mut l,
            &LogAttack {
                kind: AttackKind::Partial,
                onset_after_first_fix_s: 1.0,
                params: AttackParams::default(),
            },
        );
        assert_eq!(e, Err(AttackError::NeedsRanges("partial")));
        l.gnss.iter_mut().for_each(|f| f.fix_type = FixType::NoFix);
        let e = inject(
            &mut l,
            &LogAttack {
                kind: AttackKind::Jump,
                onset_after_first_fix_s: 1.0,
                params: AttackParams::default(),
            },
        );
        assert_eq!(e, Err(AttackError::NoFix));
    }

    /// The same attack, written by the SITL's spoofer into its own world and into a
    /// log of that world's true trajectory, pulls the fix by the same offset.
    #[test]
    fn the_injected_attack_equals_the_sitl_spoofers_on_the_same_trajectory() {
        let frame = LocalFrame::new(Geodetic::from_deg(43.0, -2.0, 100.0));
        let params = AttackParams {
            onset_step: 20,
            velocity_enu_m_s: [1.0, -0.5, 0.0],
            ..AttackParams::default()
        };
        let mut spoofer = Spoofer::new(AttackKind::ConstVelocity, &params, &frame);
        let mut base = log();
        let truths: Vec<Vector3<f64>> = base
            .gnss
            .iter()
            .map(|f| frame.geodetic_to_enu(&Geodetic::from_deg(f.lat_deg, f.lon_deg, f.alt_msl_m)))
            .collect();
        let sitl: Vec<Vector3<f64>> = truths
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let ctx = SpoofContext {
                    step: k as u32,
                    t_s: k as f64 * 0.2,
                    truth_enu_m: *p,
                    clock_bias_m: 0.0,
                    sigma_m: 0.0,
                };
                spoofer.observe(&ctx);
                spoofer.spoofed_enu_m(&ctx).0 - p
            })
            .collect();
        let before = base.clone();
        inject(
            &mut base,
            &LogAttack {
                kind: AttackKind::ConstVelocity,
                onset_after_first_fix_s: 4.0,
                params,
            },
        )
        .unwrap();
        for ((_, d), s) in offsets(&before, &base).iter().zip(&sitl) {
            assert!((d - s).norm() < 1e-4, "{d:?} vs {s:?}");
        }
    }
}
