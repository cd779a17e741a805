//! The rollback: back to a buffered state, the GNSS updates after it dropped,
//! the buffered IMU and baro re-propagated.

use super::{NavFilter, Raw, Snapshot};
use crate::nav::NavError;
use crate::nav::state::Rollback;
use crate::nav::strapdown::specific_force_and_jacobian;

impl NavFilter {
    /// Rolls back to the last buffered state at or before `t_us`, drops every
    /// GNSS update after it, re-propagates the buffered IMU samples and re-applies
    /// the buffered baro samples up to now, and leaves GNSS untrusted (it never
    /// returns by itself; call [`Self::set_gnss_trusted`]). The buffered states
    /// after the one restored are rewritten with the re-propagated (unaided) ones,
    /// so a later rollback to a time in between still finds a state. The
    /// re-propagation uses the filter's current bias setting: call
    /// [`Self::set_accel_bias_frozen`] first to re-propagate (and go on) with the
    /// bias frozen at the restored state's estimate.
    ///
    /// # Errors
    /// [`NavError::NotInitialised`]; [`NavError::NoBufferedState`] when no
    /// buffered state can be re-propagated (its IMU samples were dropped).
    pub fn rollback_to(&mut self, t_us: u64) -> Result<Rollback, NavError> {
        if !self.initialised {
            return Err(NavError::NotInitialised);
        }
        let oldest_seq = self.raw.get(0).map_or(self.next_seq, |e| e.seq);
        let usable = |s: &Snapshot| s.raw_seq >= oldest_seq;
        let mut first_usable = None;
        let mut chosen = None;
        for (j, s) in self.states.iter().enumerate() {
            if !usable(s) {
                continue;
            }
            first_usable.get_or_insert(j);
            if s.state.t_us <= t_us {
                chosen = Some(j);
            } else {
                break;
            }
        }
        let (j0, limited) = match (chosen, first_usable) {
            (Some(j), _) => (j, false),
            (None, Some(j)) => (j, true),
            (None, None) => return Err(NavError::NoBufferedState),
        };
        let snap = *self.states.get(j0).ok_or(NavError::NoBufferedState)?;
        self.restore(&snap);
        self.gnss_trusted = false;
        let mut out = Rollback {
            requested_us: t_us,
            reached_us: snap.state.t_us,
            limited,
            replayed_imu: 0,
            replayed_baro: 0,
            dropped_gnss: 0,
        };
        let mut next_state = j0 + 1;
        let start = (snap.raw_seq - oldest_seq) as usize;
        for i in start..self.raw.len() {
            let Some(entry) = self.raw.get(i).copied() else {
                break;
            };
            next_state = self.rewrite_states(next_state, entry.seq, &mut out);
            match entry.raw {
                Raw::Imu(s) => {
                    self.imu_step(&s, &specific_force_and_jacobian(&s));
                    out.replayed_imu += 1;
                }
                Raw::Baro(b) => {
                    let saved = (self.x, self.p_ref_hpa);
                    if self.baro_step(&b).is_err() {
                        (self.x, self.p_ref_hpa) = saved;
                    }
                    out.replayed_baro += 1;
                }
            }
        }
        self.rewrite_states(next_state, self.next_seq, &mut out);
        Ok(out)
    }

    /// Overwrites buffered states from index `j` whose raw_seq ≤ `seq` with the
    /// current (re-propagated) state; returns the next index to rewrite.
    fn rewrite_states(&mut self, mut j: usize, seq: u64, out: &mut Rollback) -> usize {
        let x = self.x;
        let p_ref = self.p_ref_hpa;
        while let Some(s) = self.states.get_mut(j) {
            if s.raw_seq > seq {
                break;
            }
            if s.gnss_applied {
                out.dropped_gnss += 1;
            }
            s.state = x;
            s.p_ref_hpa = p_ref;
            s.gnss_applied = false;
            j += 1;
        }
        j
    }
}
