//! The inertial samples between the link and the tick: which IMU message
//! is used, how each IMU sample gets its attitude, and on which time base it reaches
//! [`crate::monitor::Monitor::push_imu`] / [`crate::monitor::Monitor::push_baro`].
//!
//! Rules (pure, time as an argument; [`super::brain::TickBrain`] drives it):
//!
//! - **One IMU source at a time**, the best heard: HIGHRES_IMU, else SCALED_IMU, else
//!   RAW_IMU ([`ImuSource::rank`]). A better source replaces the current one at once
//!   (its buffered samples are dropped); a worse one is used only when the current
//!   one has been silent for [`SOURCE_TIMEOUT_US`] of the monitor's time.
//! - **Pairing**: samples wait in bounded buffers
//!   ([`crate::monitor::ins::MAX_SAMPLES_PER_TICK`] each, oldest dropped) until the
//!   next GNSS fix. Then each IMU sample, in stamp order, is paired with the latest
//!   ATTITUDE stamped at or before it (the attitudes of this interval and the last
//!   one of the previous), provided that attitude is at most [`MAX_ATTITUDE_AGE_US`]
//!   older; a sample without one is dropped and counted. Waiting for the fix lets an
//!   ATTITUDE that is sent after its IMU sample (ArduPilot and the SITL send both
//!   with the same stamp, the IMU first) still pair with it.
//! - **Time base**: the stamps (already checked per message by the core's
//!   [`super::clock::VehicleClock`]s) are the autopilot's boot time; the tick runs on
//!   GPS_RAW_INT.time_usec, which is boot time too on the SITL and PX4 but UNIX time
//!   on ArduPilot. A sample's tick time is its stamp plus an offset, set at the first
//!   fix after IMU samples as `fix − latest IMU stamp` (0 on the SITL, where the last
//!   sample of a tick carries the fix's stamp) and set again only when it moves by
//!   more than [`OFFSET_RESET_US`] (a reboot, a clock step): jitter never moves it.

use std::collections::VecDeque;

use super::core::BrainOutput;
use crate::link::vocab::{AttitudeRecord, BaroRecord, ImuRecord, ImuSource, Severity};
use crate::monitor::InsStatus;
use crate::monitor::decision_log::Event;
use crate::monitor::ins::MAX_SAMPLES_PER_TICK;
use crate::nav::{BaroSample, ImuSample};
use crate::time::{MonitorUs, VehicleUs};

/// A worse IMU source is taken only after the current one is silent this long, µs.
pub const SOURCE_TIMEOUT_US: u64 = 1_000_000;
/// The oldest attitude an IMU sample is paired with, µs (five 50 Hz samples).
pub const MAX_ATTITUDE_AGE_US: u64 = 100_000;
/// A new boot-to-tick offset differing by more than this replaces the old one, µs.
pub const OFFSET_RESET_US: i64 = 1_000_000;

/// Counts of the pairing.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InertialStats {
    /// IMU samples pushed to the monitor.
    pub imu_pushed: u64,
    /// Baro samples pushed to the monitor.
    pub baro_pushed: u64,
    /// IMU samples dropped: no attitude at or shortly before them.
    pub imu_unpaired: u64,
    /// IMU samples of a worse source while a better one streams (not used).
    pub imu_other_source: u64,
    /// Samples dropped because a buffer was full, or at a link loss or before home.
    pub dropped: u64,
}

/// Samples waiting for the next fix (see the module doc).
#[derive(Debug, Clone, Default)]
pub struct InertialPairing {
    source: Option<ImuSource>,
    source_seen_us: MonitorUs,
    imu: VecDeque<ImuRecord>,
    attitudes: VecDeque<AttitudeRecord>,
    baro: VecDeque<BaroRecord>,
    /// The latest attitude already consumed (pairs the first samples of the next tick).
    last_attitude: Option<AttitudeRecord>,
    offset_us: Option<i64>,
    stats: InertialStats,
}

fn push_bounded<T>(q: &mut VecDeque<T>, v: T, dropped: &mut u64) {
    if q.len() >= MAX_SAMPLES_PER_TICK {
        q.pop_front();
        *dropped += 1;
    }
    q.push_back(v);
}

impl InertialPairing {
    /// Counts so far.
    #[must_use]
    pub fn stats(&self) -> InertialStats {
        self.stats
    }

    /// The IMU message in use, once one was heard.
    #[must_use]
    pub fn source(&self) -> Option<ImuSource> {
        self.source
    }

    /// An IMU sample received at the monitor's `now_us`.
    pub fn on_imu(&mut self, now_us: MonitorUs, r: ImuRecord) {
        let take = match self.source {
            None => true,
            Some(cur) if r.source == cur => true,
            Some(cur) if r.source.rank() > cur.rank() => true,
            Some(_) => now_us.saturating_sub(self.source_seen_us) > SOURCE_TIMEOUT_US,
        };
        if !take {
            self.stats.imu_other_source += 1;
            return;
        }
        if self.source != Some(r.source) {
            if let Some(old) = self.source {
                tracing::info!(from = old.name(), to = r.source.name(), "IMU source");
            } else {
                tracing::info!(source = r.source.name(), "IMU source");
            }
            self.stats.dropped += self.imu.len() as u64;
            self.imu.clear();
            self.source = Some(r.source);
        }
        self.source_seen_us = now_us;
        push_bounded(&mut self.imu, r, &mut self.stats.dropped);
    }

    /// An ATTITUDE.
    pub fn on_attitude(&mut self, r: AttitudeRecord) {
        push_bounded(&mut self.attitudes, r, &mut self.stats.dropped);
    }

    /// A SCALED_PRESSURE.
    pub fn on_baro(&mut self, r: BaroRecord) {
        push_bounded(&mut self.baro, r, &mut self.stats.dropped);
    }

    /// Forget what waits (link lost, fixes before home); the source, the offset and
    /// the last attitude are kept.
    pub fn discard(&mut self) {
        self.stats.dropped += (self.imu.len() + self.attitudes.len() + self.baro.len()) as u64;
        self.imu.clear();
        self.attitudes.clear();
        self.baro.clear();
    }

    /// A fix at tick time `fix_t`: pair what waits and hand it on, IMU samples
    /// (in stamp order) to `imu`, baro samples to `baro`. Sorts in place and drains:
    /// no allocation per tick.
    pub fn on_fix(
        &mut self,
        fix_t: VehicleUs,
        mut imu: impl FnMut(ImuSample),
        mut baro: impl FnMut(BaroSample),
    ) {
        if let Some(latest) = self.imu.iter().map(|s| s.time_us).max() {
            let candidate = i128::from(fix_t.as_us()) - i128::from(latest.as_us());
            let candidate = i64::try_from(candidate).unwrap_or(0);
            let moved = self
                .offset_us
                .is_none_or(|o| (candidate - o).abs() > OFFSET_RESET_US);
            if moved {
                tracing::debug!(offset_us = candidate, "IMU time base set");
                self.offset_us = Some(candidate);
            }
        }
        let offset = i128::from(self.offset_us.unwrap_or(0));
        // The samples' stamps onto the tick's time (µs of the nav samples).
        let map = |t: VehicleUs| {
            u64::try_from((i128::from(t.as_us()) + offset).max(0)).unwrap_or(u64::MAX)
        };
        self.imu.make_contiguous().sort_by_key(|s| s.time_us);
        self.attitudes.make_contiguous().sort_by_key(|a| a.time_us);
        let last = self.last_attitude;
        for s in self.imu.drain(..) {
            let paired = self
                .attitudes
                .iter()
                .rev()
                .find(|a| a.time_us <= s.time_us)
                .or(last.as_ref().filter(|a| a.time_us <= s.time_us))
                .filter(|a| s.time_us.saturating_sub(a.time_us) <= MAX_ATTITUDE_AGE_US);
            let Some(a) = paired else {
                self.stats.imu_unpaired += 1;
                continue;
            };
            let [fx, fy, fz] = s.specific_force_frd_m_s2;
            imu(ImuSample {
                t_us: map(s.time_us),
                specific_force_frd_m_s2: nalgebra::Vector3::new(fx, fy, fz),
                roll_rad: a.roll_rad,
                pitch_rad: a.pitch_rad,
                yaw_rad: a.yaw_rad,
            });
            self.stats.imu_pushed += 1;
        }
        if let Some(a) = self.attitudes.back() {
            self.last_attitude = Some(*a);
        }
        self.attitudes.clear();
        self.baro.make_contiguous().sort_by_key(|b| b.time_us);
        for b in self.baro.drain(..) {
            baro(BaroSample {
                t_us: map(b.time_us),
                pressure_hpa: b.pressure_hpa,
            });
            self.stats.baro_pushed += 1;
        }
    }
}

/// What is said about the `ins` check after each tick: a change of availability
/// (the first tick counts as one) once, as an `ins_unavailable {t_us, reason}` /
/// `ins_available {t_us}` event and one STATUSTEXT; while available, the statistic as
/// NAMED_VALUE_FLOAT `ins` when it is finite (never NaN on the wire).
///
/// For people (tracing), the start-up state is routine: "not available yet" is said at
/// debug only until the IMU stream arrives, and a warning only when the check stays unavailable
/// [`INS_STARTUP_GRACE_US`] after the first tick (the streams should be there by then)
/// or when it is lost after having been available.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InsReport {
    reported: Option<InsStatus>,
    /// Unavailable since the first tick, never available yet: since when (the tick's
    /// time).
    starting_since_us: Option<VehicleUs>,
    /// The "still unavailable" warning was given.
    warned_starting: bool,
}

/// How long the `ins` check may stay unavailable from the first tick before people
/// are warned, µs (the SITL's and ArduPilot's IMU streams arrive within a few
/// seconds of the request; the filter then needs its warm-up).
pub const INS_STARTUP_GRACE_US: u64 = 30_000_000;

/// A line for people about the `ins` check: warning or info, and its text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InsLine {
    /// A warning (else info).
    pub warn: bool,
    /// The text.
    pub text: String,
}

impl InsReport {
    /// The people's line after a tick at `t_us` with `status` (see the type's doc);
    /// `changed` is whether availability changed this tick.
    fn line(&mut self, t_us: VehicleUs, status: InsStatus, changed: bool) -> Option<InsLine> {
        let first = self.reported.is_none();
        match status {
            InsStatus::Available => {
                self.starting_since_us = None;
                changed.then(|| InsLine {
                    warn: false,
                    text: "ins check available".to_owned(),
                })
            }
            InsStatus::Unavailable(reason) if changed && first => {
                // Routine until the IMU stream arrives: said at debug only; "ins check
                // available" follows, or a warning after the grace.
                self.starting_since_us = Some(t_us);
                tracing::debug!(
                    reason,
                    "ins check not available yet: waiting for the IMU stream"
                );
                None
            }
            InsStatus::Unavailable(reason) if changed => Some(InsLine {
                warn: true,
                text: format!("ins check unavailable: {reason}"),
            }),
            InsStatus::Unavailable(reason) => {
                let since = self.starting_since_us?;
                if self.warned_starting || t_us.saturating_sub(since) < INS_STARTUP_GRACE_US {
                    return None;
                }
                self.warned_starting = true;
                Some(InsLine {
                    warn: true,
                    text: format!(
                        "ins check still unavailable {} s after the first fix: {reason} (are HIGHRES_IMU/SCALED_IMU, ATTITUDE and SCALED_PRESSURE streamed?)",
                        t_us.saturating_sub(since) / 1_000_000
                    ),
                })
            }
        }
    }

    /// After the tick at `t_us`: `status` is the monitor's, `statistic` the `ins`
    /// detector's number this tick (if any). Returns the line said to people (already
    /// logged), if any.
    pub fn after_tick(
        &mut self,
        t_us: VehicleUs,
        status: InsStatus,
        statistic: Option<f64>,
        out: &mut BrainOutput,
    ) -> Option<InsLine> {
        // A change of availability, not of the reason: "no IMU yet" becoming "IMU too
        // slow" on a 2 Hz log is still the one outage, said once.
        let changed = self.reported.map(InsStatus::is_available) != Some(status.is_available());
        let line = self.line(t_us, status, changed);
        if let Some(l) = &line {
            if l.warn {
                tracing::warn!("{}", l.text);
            } else {
                tracing::info!("{}", l.text);
            }
        }
        if changed {
            self.reported = Some(status);
            match status {
                InsStatus::Available => {
                    out.events.push(Event::InsAvailable { t_us });
                    out.texts
                        .push((Severity::Notice, "driftguard: ins available".to_owned()));
                }
                InsStatus::Unavailable(reason) => {
                    out.events.push(Event::InsUnavailable {
                        t_us,
                        reason: reason.to_owned(),
                    });
                    out.texts.push((
                        Severity::Warning,
                        format!("driftguard: ins unavailable: {reason}"),
                    ));
                }
            }
        }
        if status.is_available()
            && let Some(v) = statistic.map(|v| v as f32).filter(|v| v.is_finite())
        {
            out.values.push(("ins", v));
        }
        line
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn availability_is_said_once_per_change_and_ins_is_sent_only_while_available() {
        let mut r = InsReport::default();
        let mut out = BrainOutput::default();
        let slow = InsStatus::Unavailable("IMU too slow");
        let mut said = Vec::new();
        let steps = [
            (slow, Some(1.0)),
            (slow, None),
            (InsStatus::Available, Some(2.5)),
            (InsStatus::Available, Some(f64::NAN)),
            (InsStatus::Available, Some(3.0)),
            (InsStatus::Unavailable("no IMU"), Some(4.0)),
            (InsStatus::Unavailable("no IMU"), None),
            (InsStatus::Unavailable("IMU stale"), None),
        ];
        for (k, (status, v)) in steps.into_iter().enumerate() {
            out.events.clear();
            out.texts.clear();
            out.values.clear();
            r.after_tick(VehicleUs::from_us(k as u64 * 200_000), status, v, &mut out);
            said.push((out.events.clone(), out.texts.len(), out.values.clone()));
        }
        let events: Vec<Event> = said.iter().flat_map(|s| s.0.clone()).collect();
        assert_eq!(
            events,
            [
                Event::InsUnavailable {
                    t_us: VehicleUs::from_us(0),
                    reason: "IMU too slow".to_owned()
                },
                Event::InsAvailable {
                    t_us: VehicleUs::from_us(400_000)
                },
                Event::InsUnavailable {
                    t_us: VehicleUs::from_us(1_000_000),
                    reason: "no IMU".to_owned()
                },
            ]
        );
        assert_eq!(
            said.iter().map(|s| s.1).collect::<Vec<_>>(),
            [1, 0, 1, 0, 0, 1, 0, 0],
            "one STATUSTEXT per change of availability (not of the reason)"
        );
        let values: Vec<Vec<(&str, f32)>> = said.iter().map(|s| s.2.clone()).collect();
        assert_eq!(
            values,
            [
                vec![],
                vec![],
                vec![("ins", 2.5)],
                vec![],
                vec![("ins", 3.0)],
                vec![],
                vec![],
                vec![]
            ],
            "only while available, never NaN"
        );
        let line = Event::InsUnavailable {
            t_us: VehicleUs::from_us(5),
            reason: "IMU too slow".to_owned(),
        }
        .to_line()
        .unwrap_or_default();
        assert_eq!(
            line,
            r#"{"event":"ins_unavailable","t_us":5,"reason":"IMU too slow"}"#
        );
    }

    #[test]
    fn a_start_without_imu_is_info_and_a_warning_only_when_it_lasts_or_is_lost() {
        let mut r = InsReport::default();
        let slow = InsStatus::Unavailable("IMU too slow");
        let mut said = Vec::new();
        let mut out = BrainOutput::default();
        let mut tick = |r: &mut InsReport, t_s: f64, status: InsStatus| {
            r.after_tick(
                VehicleUs::from_us((t_s * 1e6) as u64),
                status,
                None,
                &mut out,
            )
            .map(|l| (t_s, l.warn))
        };
        said.extend(tick(&mut r, 0.0, slow));
        said.extend(tick(&mut r, 7.0, InsStatus::Available));
        assert_eq!(said, [(7.0, false)], "a routine start: one info line");
        said.clear();
        said.extend(tick(&mut r, 8.0, InsStatus::Unavailable("IMU stale")));
        assert_eq!(said, [(8.0, true)], "lost after being available: a warning");
        // Never available: one warning after the grace, then quiet.
        let mut r = InsReport::default();
        let mut said = Vec::new();
        for k in 0..=400 {
            said.extend(tick(&mut r, f64::from(k) * 0.2, slow));
        }
        assert_eq!(said, [(30.0, true)]);
    }

    fn imu(source: ImuSource, t_us: u64, fx: f64) -> ImuRecord {
        ImuRecord {
            source,
            time_us: VehicleUs::from_us(t_us),
            specific_force_frd_m_s2: [fx, 0.0, -9.8],
        }
    }

    fn att(t_us: u64, yaw: f64) -> AttitudeRecord {
        AttitudeRecord {
            time_us: VehicleUs::from_us(t_us),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: yaw,
        }
    }

    fn run(p: &mut InertialPairing, fix_t_us: u64) -> (Vec<ImuSample>, Vec<BaroSample>) {
        let (mut i, mut b) = (Vec::new(), Vec::new());
        p.on_fix(VehicleUs::from_us(fix_t_us), |s| i.push(s), |s| b.push(s));
        (i, b)
    }

    #[test]
    fn each_imu_sample_takes_the_latest_attitude_at_or_before_it() {
        let mut p = InertialPairing::default();
        // Lockstep order: each IMU sample before its ATTITUDE of the same stamp.
        for k in 1..=3u64 {
            p.on_imu(
                MonitorUs::from_us(0),
                imu(ImuSource::HighresImu, k * 20_000, k as f64),
            );
            p.on_attitude(att(k * 20_000, k as f64 * 0.1));
        }
        p.on_baro(BaroRecord {
            time_us: VehicleUs::from_us(60_000),
            pressure_hpa: 1_000.0,
        });
        let (i, b) = run(&mut p, 60_000);
        assert_eq!(i.len(), 3);
        for (k, s) in i.iter().enumerate() {
            let k = k as f64 + 1.0;
            assert_eq!(s.specific_force_frd_m_s2.x, k);
            assert!(
                (s.yaw_rad - k * 0.1).abs() < 1e-12,
                "paired with its own stamp"
            );
        }
        assert_eq!(i[2].t_us, 60_000, "the SITL's time base: offset 0");
        assert_eq!(b.len(), 1);
        // The next tick's first sample arrives before any new attitude: it pairs with
        // the last one of the previous tick.
        p.on_imu(
            MonitorUs::from_us(1),
            imu(ImuSource::HighresImu, 80_000, 4.0),
        );
        let (i, _) = run(&mut p, 80_000);
        assert_eq!(i.len(), 1);
        assert!((i[0].yaw_rad - 0.3).abs() < 1e-12);
        // Without any attitude close enough: dropped and counted.
        p.on_imu(
            MonitorUs::from_us(2),
            imu(ImuSource::HighresImu, 500_000, 5.0),
        );
        let (i, _) = run(&mut p, 500_000);
        assert!(i.is_empty());
        assert_eq!(p.stats().imu_unpaired, 1);
        assert_eq!(p.stats().imu_pushed, 4);
    }

    #[test]
    fn the_best_imu_source_is_used_alone() {
        let mut p = InertialPairing::default();
        p.on_attitude(att(0, 0.0));
        p.on_imu(MonitorUs::from_us(0), imu(ImuSource::RawImu, 10_000, 1.0));
        p.on_imu(
            MonitorUs::from_us(1),
            imu(ImuSource::HighresImu, 10_000, 2.0),
        );
        p.on_imu(
            MonitorUs::from_us(2),
            imu(ImuSource::ScaledImu, 10_000, 3.0),
        );
        p.on_imu(MonitorUs::from_us(3), imu(ImuSource::RawImu, 20_000, 1.0));
        p.on_imu(
            MonitorUs::from_us(4),
            imu(ImuSource::HighresImu, 20_000, 2.0),
        );
        let (i, _) = run(&mut p, 20_000);
        assert_eq!(p.source(), Some(ImuSource::HighresImu));
        assert_eq!(i.len(), 2);
        assert!(i.iter().all(|s| s.specific_force_frd_m_s2.x == 2.0));
        assert_eq!(p.stats().imu_other_source, 2);
        // HIGHRES_IMU silent for more than a second: SCALED_IMU takes over.
        p.on_attitude(att(2_000_000, 0.0));
        p.on_imu(
            MonitorUs::from_us(2_000_000),
            imu(ImuSource::ScaledImu, 2_000_000, 3.0),
        );
        let (i, _) = run(&mut p, 2_000_000);
        assert_eq!(p.source(), Some(ImuSource::ScaledImu));
        assert_eq!(i.len(), 1);
    }

    #[test]
    fn a_unix_time_fix_clock_maps_boot_stamps_by_one_steady_offset() {
        let mut p = InertialPairing::default();
        let epoch = 1_800_000_000_000_000u64;
        let mut times = Vec::new();
        for k in 1..=20u64 {
            let t = k * 20_000;
            p.on_attitude(att(t, 0.0));
            p.on_imu(MonitorUs::from_us(t), imu(ImuSource::HighresImu, t, 0.0));
            if k % 10 == 0 {
                // The fix arrives a little late (jitter): the offset does not move.
                let (i, _) = run(&mut p, epoch + t + 3_000 * (k / 10));
                times.extend(i.iter().map(|s| s.t_us));
            }
        }
        assert_eq!(times.len(), 20);
        assert!(times.windows(2).all(|w| w[1] == w[0] + 20_000), "{times:?}");
        assert_eq!(times[9], epoch + 200_000 + 3_000);
    }

    #[test]
    fn buffers_are_bounded() {
        let mut p = InertialPairing::default();
        for k in 0..1_000u64 {
            p.on_imu(
                MonitorUs::from_us(k),
                imu(ImuSource::HighresImu, k * 1_000, 0.0),
            );
            p.on_attitude(att(k * 1_000, 0.0));
        }
        let (i, _) = run(&mut p, 1_000_000);
        assert_eq!(i.len(), MAX_SAMPLES_PER_TICK);
        assert!(p.stats().dropped >= 2 * (1_000 - MAX_SAMPLES_PER_TICK as u64));
    }
}
