//! Uniform experience replay: a ring buffer of transitions
//! `(Φ_t, a_t, r_t, Φ_{t+1}, terminal)` stored as flat f32 columns.
//!
//! Capacity is fixed (the paper's 1e6) but memory grows lazily with the
//! number of transitions actually pushed; once full, the oldest transition
//! is overwritten. Sampling is uniform with replacement from a seeded RNG.

use driftguard_sitl::rng::Rng;
use rand_core::RngCore;

/// A sampled minibatch, row-major (`n × dim` per field).
#[derive(Debug, Clone, Default)]
pub struct Batch {
    /// Rows in the batch.
    pub n: usize,
    /// States Φ_t.
    pub state: Vec<f32>,
    /// Actions a_t.
    pub action: Vec<f32>,
    /// Rewards r_t.
    pub reward: Vec<f32>,
    /// Next states Φ_{t+1}.
    pub next_state: Vec<f32>,
    /// 1 if Φ_{t+1} is absorbing (goal, collision, left the arena), else 0.
    pub terminal: Vec<f32>,
}

/// The replay buffer.
#[derive(Debug, Clone)]
pub struct Replay {
    capacity: usize,
    state_dim: usize,
    action_dim: usize,
    state: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_state: Vec<f32>,
    terminal: Vec<f32>,
    len: usize,
    next: usize,
}

impl Replay {
    /// An empty buffer holding at most `capacity` transitions (at least 1).
    pub fn new(capacity: usize, state_dim: usize, action_dim: usize) -> Self {
        Self {
            capacity: capacity.max(1),
            state_dim,
            action_dim,
            state: Vec::new(),
            action: Vec::new(),
            reward: Vec::new(),
            next_state: Vec::new(),
            terminal: Vec::new(),
            len: 0,
            next: 0,
        }
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Store one transition (slices of the buffer's state/action widths;
    /// longer slices are truncated, shorter ones zero-padded).
    pub fn push(
        &mut self,
        state: &[f32],
        action: &[f32],
        reward: f32,
        next_state: &[f32],
        terminal: bool,
    ) {
        let (sd, ad) = (self.state_dim, self.action_dim);
        let t = if terminal { 1.0 } else { 0.0 };
        if self.len < self.capacity {
            extend_padded(&mut self.state, state, sd);
            extend_padded(&mut self.action, action, ad);
            self.reward.push(reward);
            extend_padded(&mut self.next_state, next_state, sd);
            self.terminal.push(t);
            self.len += 1;
            self.next = self.len % self.capacity;
        } else {
            let i = self.next;
            write_padded(&mut self.state[i * sd..(i + 1) * sd], state);
            write_padded(&mut self.action[i * ad..(i + 1) * ad], action);
            self.reward[i] = reward;
            write_padded(&mut self.next_state[i * sd..(i + 1) * sd], next_state);
            self.terminal[i] = t;
            self.next = (i + 1) % self.capacity;
        }
    }

    /// Draw `n` transitions uniformly with replacement into `out`
    /// (nothing is drawn from an empty buffer: `out.n` becomes 0).
    pub fn sample(&self, n: usize, rng: &mut Rng, out: &mut Batch) {
        let (sd, ad) = (self.state_dim, self.action_dim);
        out.state.clear();
        out.action.clear();
        out.reward.clear();
        out.next_state.clear();
        out.terminal.clear();
        if self.len == 0 {
            out.n = 0;
            return;
        }
        out.n = n;
        for _ in 0..n {
            // Lemire-free modulo: the bias for len ≤ 1e6 against 2⁶⁴ is < 1e-13.
            let i = (rng.next_u64() % self.len as u64) as usize;
            out.state
                .extend_from_slice(&self.state[i * sd..(i + 1) * sd]);
            out.action
                .extend_from_slice(&self.action[i * ad..(i + 1) * ad]);
            out.reward.push(self.reward[i]);
            out.next_state
                .extend_from_slice(&self.next_state[i * sd..(i + 1) * sd]);
            out.terminal.push(self.terminal[i]);
        }
    }
}

fn extend_padded(dst: &mut Vec<f32>, src: &[f32], width: usize) {
    let k = src.len().min(width);
    dst.extend_from_slice(&src[..k]);
    dst.resize(dst.len() + (width - k), 0.0);
}

fn write_padded(dst: &mut [f32], src: &[f32]) {
    let k = src.len().min(dst.len());
    dst[..k].copy_from_slice(&src[..k]);
    dst[k..].fill(0.0);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_overwrites_oldest_and_samples_stored_rows() {
        let mut r = Replay::new(3, 2, 1);
        for i in 0..5 {
            let x = i as f32;
            r.push(&[x, x], &[x], x, &[x + 1.0, x + 1.0], i == 4);
        }
        assert_eq!(r.len(), 3);
        let mut rng = driftguard_sitl::rng::seeded(1);
        let mut b = Batch::default();
        r.sample(200, &mut rng, &mut b);
        assert_eq!(b.n, 200);
        let mut seen = [false; 5];
        for k in 0..b.n {
            let x = b.reward[k];
            assert_eq!(b.state[2 * k], x);
            assert_eq!(b.next_state[2 * k + 1], x + 1.0);
            assert_eq!(b.terminal[k], if x == 4.0 { 1.0 } else { 0.0 });
            seen[x as usize] = true;
        }
        // Only the three newest (2, 3, 4) survive.
        assert_eq!(seen, [false, false, true, true, true]);
    }

    #[test]
    fn empty_buffer_samples_nothing() {
        let r = Replay::new(10, 2, 1);
        let mut b = Batch::default();
        r.sample(4, &mut driftguard_sitl::rng::seeded(1), &mut b);
        assert_eq!(b.n, 0);
        assert!(b.state.is_empty());
    }
}
