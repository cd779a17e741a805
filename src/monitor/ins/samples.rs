//! The samples that arrive between two fixes and the check's status: the
//! interface the daemon and the evaluation push samples through
//! ([`crate::monitor::Monitor::push_imu`], [`crate::monitor::Monitor::push_baro`]) and
//! read the check's availability from ([`crate::monitor::Monitor::ins_status`]). The
//! buffer is bounded: at most [`MAX_SAMPLES_PER_TICK`] of each kind are kept between
//! two ticks (the oldest dropped and counted), so a flood cannot grow memory.

use std::collections::VecDeque;

use crate::nav::{BaroSample, ImuSample};

/// Samples of one kind kept between two ticks: 4 s of a 50 Hz IMU at a 5 Hz fix
/// rate is 200; a gap longer than that makes `ins` unavailable anyway.
pub const MAX_SAMPLES_PER_TICK: usize = 256;

/// Whether the `ins` check runs, and if not why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InsStatus {
    /// The filter is aligned and fed: the `ins` statistic is computed each tick.
    Available,
    /// Not running; the reason in words (no IMU, stale IMU, IMU too slow, no attitude,
    /// not aligned yet, …). The q-based detectors keep running.
    Unavailable(&'static str),
}

impl InsStatus {
    /// True when available.
    #[must_use]
    pub fn is_available(self) -> bool {
        matches!(self, Self::Available)
    }
}

/// The samples that arrived since the last tick (bounded, oldest dropped).
#[derive(Debug, Clone, Default)]
pub struct SampleBuffer {
    imu: VecDeque<ImuSample>,
    baro: VecDeque<BaroSample>,
    dropped: u64,
}

impl SampleBuffer {
    /// Queue an IMU sample; the oldest goes when full.
    pub fn push_imu(&mut self, s: ImuSample) {
        if self.imu.len() >= MAX_SAMPLES_PER_TICK {
            self.imu.pop_front();
            self.dropped += 1;
        }
        self.imu.push_back(s);
    }

    /// Queue a baro sample; the oldest goes when full.
    pub fn push_baro(&mut self, s: BaroSample) {
        if self.baro.len() >= MAX_SAMPLES_PER_TICK {
            self.baro.pop_front();
            self.dropped += 1;
        }
        self.baro.push_back(s);
    }

    /// Take the IMU samples queued so far, in arrival order.
    pub fn drain_imu(&mut self) -> std::collections::vec_deque::Drain<'_, ImuSample> {
        self.imu.drain(..)
    }

    /// Take the baro samples queued so far, in arrival order.
    pub fn drain_baro(&mut self) -> std::collections::vec_deque::Drain<'_, BaroSample> {
        self.baro.drain(..)
    }

    /// Samples dropped because the buffer was full.
    #[must_use]
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Forget everything queued.
    pub fn clear(&mut self) {
        self.imu.clear();
        self.baro.clear();
    }
}
