//! The spoofer: the paper's drift (eq 13–14) and an attack library.
//!
//! The paper's attack: P_spoof = (1 − α_t)·P_t + α_t·P_tar (eq 13) with
//! α_t = min(1, (t − t_start)/T_drift) counted in steps, and every
//! pseudorange regenerated as κ̂_i = ‖P_spoof − S_i‖ + b + ε_i (eq 14 plus the
//! usual code noise), using the receiver's own clock bias b, so the set stays
//! self-consistent: the receiver's χ² test cannot see it.
//!
//! The library (command-line names in brackets), all with onset `t_start` =
//! [`AttackParams::onset_step`] and active until [`AttackParams::end_step`]
//! (or the end of the run):
//! - `drift`: eq 13–14 exactly.
//! - `jump`: P_spoof = P + Δ, Δ = [`AttackParams::jump_offset_enu_m`], from the onset.
//! - `const-velocity`: P_spoof = P + v·(t − t_onset), v = [`AttackParams::velocity_enu_m_s`].
//! - `ramp`: the drag accelerates from rest: P_spoof = P + ½·a·(t − t_onset)²·û,
//!   a = [`AttackParams::ramp_accel_m_s2`], û = v/‖v‖ the unit direction of the
//!   const-velocity drag (East if v = 0), so both drags pull the same way; its
//!   velocity a·(t − t_onset) starts at zero, with no step at the onset.
//! - `smooth-drift`: eq 13 with α replaced by the smoothstep s(α) = 3α² − 2α³,
//!   so dP_spoof/dt is continuous at the onset (and at the end of the drift): C1.
//! - `altitude`: P_spoof = P + α·h·U (up only), h = [`AttackParams::altitude_offset_m`].
//! - `time-push`: position untouched, the clock pushed: b' = b + ḃ·(t − t_onset),
//!   ḃ = [`AttackParams::clock_push_m_per_s`].
//! - `partial`: only the first ⌈f·N⌉ satellites (in id order) carry the eq 13
//!   ranges, f = [`AttackParams::partial_fraction`]; the others stay genuine,
//!   so the set is inconsistent and χ² rises.
//! - `replay` (meaconing): ranges as from the true position τ seconds ago
//!   (τ = [`AttackParams::replay_delay_s`]) plus the delay c·τ on the clock,
//!   with today's satellite positions (their motion during τ is ignored).
//!   The spoofer keeps a bounded history of true positions ([`REPLAY_HISTORY`]
//!   samples), so [`Spoofer::apply`] must be called every tick, active or not.
//!
//! Invariants: a spoofer draws ⌈M/2⌉ Box–Muller pairs for M regenerated
//! pseudoranges (see [`super::gaussian_pair`]) and none when inactive; it
//! never allocates after construction.

use super::{Measurement, SPEED_OF_LIGHT_M_S, gaussian_pair};
use crate::geo::LocalFrame;
use crate::rng::Rng;
use nalgebra::Vector3;
use serde::Deserialize;
use std::collections::VecDeque;
use std::fmt;
use std::str::FromStr;

/// Most true-position samples the replay attack keeps.
pub const REPLAY_HISTORY: usize = 4096;

/// The attacks, by their command-line names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum AttackKind {
    /// The paper's drift, eq 13–14 (`drift`).
    #[value(name = "drift")]
    Drift,
    /// Constant offset from the onset (`jump`).
    #[value(name = "jump")]
    Jump,
    /// Offset growing at a constant velocity (`const-velocity`).
    #[value(name = "const-velocity")]
    ConstVelocity,
    /// Drift with a smoothstep profile, no kink at the onset (`smooth-drift`).
    #[value(name = "smooth-drift")]
    SmoothDrift,
    /// Up-only drift (`altitude`).
    #[value(name = "altitude")]
    Altitude,
    /// Clock pushed, position unchanged (`time-push`).
    #[value(name = "time-push")]
    TimePush,
    /// Only a subset of satellites spoofed (`partial`).
    #[value(name = "partial")]
    Partial,
    /// Meaconing: delayed replay (`replay`).
    #[value(name = "replay")]
    Replay,
    /// Offset growing at a constant acceleration from rest (`ramp`).
    #[value(name = "ramp")]
    Ramp,
}

impl AttackKind {
    /// Every attack, in documentation order.
    pub const ALL: [AttackKind; 9] = [
        AttackKind::Drift,
        AttackKind::Jump,
        AttackKind::ConstVelocity,
        AttackKind::SmoothDrift,
        AttackKind::Altitude,
        AttackKind::TimePush,
        AttackKind::Partial,
        AttackKind::Replay,
        AttackKind::Ramp,
    ];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            AttackKind::Drift => "drift",
            AttackKind::Jump => "jump",
            AttackKind::ConstVelocity => "const-velocity",
            AttackKind::SmoothDrift => "smooth-drift",
            AttackKind::Altitude => "altitude",
            AttackKind::TimePush => "time-push",
            AttackKind::Partial => "partial",
            AttackKind::Replay => "replay",
            AttackKind::Ramp => "ramp",
        }
    }
}

impl fmt::Display for AttackKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An attack name that is not one of [`AttackKind::ALL`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown attack {0:?} (expected one of: drift, jump, const-velocity, smooth-drift, altitude, time-push, partial, replay, ramp)"
)]
pub struct UnknownAttack(pub String);

impl FromStr for AttackKind {
    type Err = UnknownAttack;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        AttackKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| UnknownAttack(s.to_owned()))
    }
}

/// Every attack's parameters (the scenario's `[attack]` table); the command
/// line picks which attack runs. Every field has a default, so a scenario may
/// give only onset, duration and target.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AttackParams {
    /// Onset step t_start. Default 100 (the paper's).
    pub onset_step: u32,
    /// T_drift in steps (the paper's 50): drift, smooth-drift, altitude and
    /// partial reach full strength after it. 0 means at once.
    pub duration_steps: u32,
    /// P_tar, local ENU metres. Default the origin (the paper's).
    pub target_enu_m: [f64; 3],
    /// First step at which the attack is over; `None` (default): never.
    pub end_step: Option<u32>,
    /// `jump`: offset Δ, local ENU metres. Default [40, −30, 0].
    pub jump_offset_enu_m: [f64; 3],
    /// `const-velocity`: drift velocity v, ENU m/s. Default [1.5, 1.0, 0].
    pub velocity_enu_m_s: [f64; 3],
    /// `altitude`: final upward offset h, metres. Default 30.
    pub altitude_offset_m: f64,
    /// `time-push`: clock push rate ḃ, metres per second. Default 30 (100 ns/s).
    pub clock_push_m_per_s: f64,
    /// `partial`: fraction f of the visible satellites spoofed, in (0, 1]. Default 0.5.
    pub partial_fraction: f64,
    /// `replay`: delay τ, seconds, in (0, 60]. Default 2.
    pub replay_delay_s: f64,
    /// `ramp`: acceleration a of the drag along û =
    /// [`velocity_enu_m_s`](Self::velocity_enu_m_s)/‖·‖, m/s², > 0. Default 0.05.
    pub ramp_accel_m_s2: f64,
}

impl Default for AttackParams {
    fn default() -> Self {
        Self {
            onset_step: 100,
            duration_steps: 50,
            target_enu_m: [0.0, 0.0, 0.0],
            end_step: None,
            jump_offset_enu_m: [40.0, -30.0, 0.0],
            velocity_enu_m_s: [1.5, 1.0, 0.0],
            altitude_offset_m: 30.0,
            clock_push_m_per_s: 30.0,
            partial_fraction: 0.5,
            replay_delay_s: 2.0,
            ramp_accel_m_s2: 0.05,
        }
    }
}

/// A bad attack parameter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("attack: {field}: {reason}")]
pub struct AttackParamError {
    pub field: &'static str,
    pub reason: String,
}

impl AttackParams {
    /// Check the values.
    ///
    /// # Errors
    /// A non-finite number, `end_step` not after `onset_step`, a partial
    /// fraction outside (0, 1], a replay delay outside (0, 60] s or a ramp
    /// acceleration not > 0, naming the field.
    pub fn validate(&self) -> Result<(), AttackParamError> {
        let bad = |field: &'static str, reason: String| Err(AttackParamError { field, reason });
        let vecs = [
            ("attack.target_enu_m", self.target_enu_m),
            ("attack.jump_offset_enu_m", self.jump_offset_enu_m),
            ("attack.velocity_enu_m_s", self.velocity_enu_m_s),
        ];
        for (field, v) in vecs {
            if !v.iter().all(|x| x.is_finite()) {
                return bad(field, format!("must be finite, got {v:?}"));
            }
        }
        for (field, v) in [
            ("attack.altitude_offset_m", self.altitude_offset_m),
            ("attack.clock_push_m_per_s", self.clock_push_m_per_s),
        ] {
            if !v.is_finite() {
                return bad(field, format!("must be finite, got {v}"));
            }
        }
        if let Some(end) = self.end_step
            && end <= self.onset_step
        {
            return bad(
                "attack.end_step",
                format!("must be after onset_step {}, got {end}", self.onset_step),
            );
        }
        if !(self.partial_fraction > 0.0 && self.partial_fraction <= 1.0) {
            return bad(
                "attack.partial_fraction",
                format!("must lie in (0, 1], got {}", self.partial_fraction),
            );
        }
        if !(self.replay_delay_s > 0.0 && self.replay_delay_s <= 60.0) {
            return bad(
                "attack.replay_delay_s",
                format!("must lie in (0, 60] s, got {}", self.replay_delay_s),
            );
        }
        if !(self.ramp_accel_m_s2.is_finite() && self.ramp_accel_m_s2 > 0.0) {
            return bad(
                "attack.ramp_accel_m_s2",
                format!("must be > 0 and finite, got {}", self.ramp_accel_m_s2),
            );
        }
        Ok(())
    }

    /// û, the unit direction of the const-velocity drag
    /// ([`velocity_enu_m_s`](Self::velocity_enu_m_s)/‖·‖), which `ramp` shares;
    /// East (1, 0, 0) if that velocity is zero.
    pub fn drag_direction_enu(&self) -> Vector3<f64> {
        let v = Vector3::from(self.velocity_enu_m_s);
        let n = v.norm();
        if n > 0.0 && n.is_finite() {
            v / n
        } else {
            Vector3::x()
        }
    }
}

/// What the spoofer knows this tick.
#[derive(Debug, Clone, Copy)]
pub struct SpoofContext {
    pub step: u32,
    pub t_s: f64,
    /// True position, local ENU metres.
    pub truth_enu_m: Vector3<f64>,
    /// The receiver clock bias b the spoofer aligns to, metres.
    pub clock_bias_m: f64,
    /// Code noise σ, metres.
    pub sigma_m: f64,
}

/// The spoofer.
#[derive(Debug, Clone)]
pub struct Spoofer {
    pub kind: AttackKind,
    params: AttackParams,
    frame: LocalFrame,
    /// t_s of the first active tick seen.
    onset_t_s: Option<f64>,
    /// (t_s, true ENU position) for `replay`, oldest first.
    history: VecDeque<(f64, Vector3<f64>)>,
}

impl Spoofer {
    /// A spoofer for `kind` with the scenario's parameters (validate them
    /// first with [`AttackParams::validate`]; out-of-range values are clamped).
    pub fn new(kind: AttackKind, params: &AttackParams, frame: &LocalFrame) -> Self {
        let cap = if kind == AttackKind::Replay {
            REPLAY_HISTORY
        } else {
            0
        };
        Self {
            kind,
            params: params.clone(),
            frame: *frame,
            onset_t_s: None,
            history: VecDeque::with_capacity(cap),
        }
    }

    /// The parameters in use.
    pub fn params(&self) -> &AttackParams {
        &self.params
    }

    /// Is the attack active at `step`?
    pub fn active(&self, step: u32) -> bool {
        step >= self.params.onset_step && self.params.end_step.is_none_or(|end| step < end)
    }

    /// α_t = min(1, (t − t_start)/T_drift) of eq 13 (0 before the onset).
    pub fn alpha(&self, step: u32) -> f64 {
        if step < self.params.onset_step {
            return 0.0;
        }
        if self.params.duration_steps == 0 {
            return 1.0;
        }
        (f64::from(step - self.params.onset_step) / f64::from(self.params.duration_steps)).min(1.0)
    }

    /// The position the spoofed ranges (of the spoofed satellites) encode,
    /// local ENU metres, and the extra clock offset, metres. Pure given the
    /// recorded onset time and history.
    pub fn spoofed_enu_m(&self, ctx: &SpoofContext) -> (Vector3<f64>, f64) {
        let p = ctx.truth_enu_m;
        if !self.active(ctx.step) {
            return (p, 0.0);
        }
        let tar = Vector3::from(self.params.target_enu_m);
        let alpha = self.alpha(ctx.step);
        let since_s = (ctx.t_s - self.onset_t_s.unwrap_or(ctx.t_s)).max(0.0);
        match self.kind {
            // eq 13
            AttackKind::Drift | AttackKind::Partial => ((1.0 - alpha) * p + alpha * tar, 0.0),
            AttackKind::Jump => (p + Vector3::from(self.params.jump_offset_enu_m), 0.0),
            AttackKind::ConstVelocity => (
                p + Vector3::from(self.params.velocity_enu_m_s) * since_s,
                0.0,
            ),
            AttackKind::Ramp => (
                p + self.params.drag_direction_enu()
                    * (0.5 * self.params.ramp_accel_m_s2 * since_s * since_s),
                0.0,
            ),
            AttackKind::SmoothDrift => {
                let s = alpha * alpha * (3.0 - 2.0 * alpha);
                ((1.0 - s) * p + s * tar, 0.0)
            }
            AttackKind::Altitude => (
                p + Vector3::new(0.0, 0.0, alpha * self.params.altitude_offset_m),
                0.0,
            ),
            AttackKind::TimePush => (p, self.params.clock_push_m_per_s * since_s),
            AttackKind::Replay => {
                let tau = self.params.replay_delay_s;
                (
                    self.replayed_enu_m(ctx.t_s - tau, p),
                    SPEED_OF_LIGHT_M_S * tau,
                )
            }
        }
    }

    /// The newest recorded true position at or before `t_s` (the oldest one
    /// if none is that old, `now` if nothing was recorded).
    fn replayed_enu_m(&self, t_s: f64, now: Vector3<f64>) -> Vector3<f64> {
        let mut best = None;
        for (t, p) in self.history.iter().rev() {
            if *t <= t_s + 1e-9 {
                best = Some(*p);
                break;
            }
        }
        best.or_else(|| self.history.front().map(|(_, p)| *p))
            .unwrap_or(now)
    }

    /// The spoofer's state for this tick without touching any range: records what
    /// `replay` needs and, at the first active tick, the onset time. True while the
    /// attack is active. [`Spoofer::apply`] calls it; an attack written into a
    /// recorded position (a flight log's fixes) calls it, then
    /// [`Spoofer::spoofed_enu_m`] and [`Spoofer::spoofed_velocity_enu`].
    pub fn observe(&mut self, ctx: &SpoofContext) -> bool {
        self.record(ctx);
        if !self.active(ctx.step) {
            return false;
        }
        if self.onset_t_s.is_none() {
            self.onset_t_s = Some(ctx.t_s);
        }
        true
    }

    fn record(&mut self, ctx: &SpoofContext) {
        if self.kind != AttackKind::Replay {
            return;
        }
        let horizon = ctx.t_s - self.params.replay_delay_s;
        // Keep two samples at or before the horizon (the replayed position and
        // the one before it, for the replayed velocity); drop the older ones.
        while self.history.len() >= 3 && self.history.get(2).is_some_and(|(t, _)| *t <= horizon) {
            self.history.pop_front();
        }
        if self.history.len() >= REPLAY_HISTORY {
            self.history.pop_front();
        }
        self.history.push_back((ctx.t_s, ctx.truth_enu_m));
    }

    /// The velocity the spoofed range rates encode (a velocity-consistent
    /// spoofer: its Doppler is the time derivative of the position it fakes),
    /// local ENU m/s, and the extra clock drift, m/s. `truth_vel_enu_m_s` is
    /// the true velocity and `dt_s` the tick (α of eq 13 counts ticks, so
    /// α̇ = 1/(T_drift·dt) while α < 1). Call after [`Spoofer::apply`] of the
    /// same tick (it records the onset).
    /// - drift, partial: d/dt[(1 − α)P + αP_tar] = (1 − α)v + α̇(P_tar − P);
    /// - smooth-drift: the same with s(α), ṡ = 6α(1 − α)α̇;
    /// - jump: v (an offset has no rate); const-velocity: v + v_d;
    /// - ramp: v + a·(t − t_onset)·û; altitude: v + α̇·h·U;
    /// - time-push: v, the clock drifting at ḃ; replay: the recorded true
    ///   velocity τ ago (the difference of the two recorded positions at or
    ///   before t − τ over their interval).
    pub fn spoofed_velocity_enu(
        &self,
        ctx: &SpoofContext,
        truth_vel_enu_m_s: &Vector3<f64>,
        dt_s: f64,
    ) -> (Vector3<f64>, f64) {
        let v = *truth_vel_enu_m_s;
        if !self.active(ctx.step) {
            return (v, 0.0);
        }
        let p = ctx.truth_enu_m;
        let tar = Vector3::from(self.params.target_enu_m);
        let alpha = self.alpha(ctx.step);
        let alpha_rate = if self.params.duration_steps > 0 && alpha < 1.0 && dt_s > 0.0 {
            1.0 / (f64::from(self.params.duration_steps) * dt_s)
        } else {
            0.0
        };
        let since_s = (ctx.t_s - self.onset_t_s.unwrap_or(ctx.t_s)).max(0.0);
        match self.kind {
            AttackKind::Drift | AttackKind::Partial => {
                ((1.0 - alpha) * v + alpha_rate * (tar - p), 0.0)
            }
            AttackKind::SmoothDrift => {
                let s = alpha * alpha * (3.0 - 2.0 * alpha);
                let s_rate = 6.0 * alpha * (1.0 - alpha) * alpha_rate;
                ((1.0 - s) * v + s_rate * (tar - p), 0.0)
            }
            AttackKind::Jump => (v, 0.0),
            AttackKind::ConstVelocity => (v + Vector3::from(self.params.velocity_enu_m_s), 0.0),
            AttackKind::Ramp => (
                v + self.params.drag_direction_enu() * (self.params.ramp_accel_m_s2 * since_s),
                0.0,
            ),
            AttackKind::Altitude => (
                v + Vector3::new(0.0, 0.0, alpha_rate * self.params.altitude_offset_m),
                0.0,
            ),
            AttackKind::TimePush => (v, self.params.clock_push_m_per_s),
            AttackKind::Replay => (
                self.replayed_velocity_enu(ctx.t_s - self.params.replay_delay_s, v),
                0.0,
            ),
        }
    }

    /// The recorded true velocity at `t_s`: the last two recorded positions at or
    /// before it, differenced; zero while fewer than two are that old (the
    /// replayed position is then held, [`Self::replayed_enu_m`]); `now` with no
    /// history at all.
    fn replayed_velocity_enu(&self, t_s: f64, now: Vector3<f64>) -> Vector3<f64> {
        if self.history.is_empty() {
            return now;
        }
        let mut at_or_before = self.history.iter().rev().filter(|(t, _)| *t <= t_s + 1e-9);
        match (at_or_before.next(), at_or_before.next()) {
            (Some((t1, p1)), Some((t0, p0))) if t1 > t0 => (p1 - p0) / (t1 - t0),
            _ => Vector3::zeros(),
        }
    }

    /// How many of this tick's `n` measurements (the first ones) [`Spoofer::apply`]
    /// and [`Spoofer::apply_rates`] rewrite at `step`: 0 while inactive.
    pub fn rewritten(&self, step: u32, n: usize) -> usize {
        if self.active(step) {
            self.spoofed_count(n)
        } else {
            0
        }
    }

    /// How many of `n` measurements the attack rewrites (the first ones).
    fn spoofed_count(&self, n: usize) -> usize {
        match self.kind {
            AttackKind::Partial => {
                ((self.params.partial_fraction.clamp(0.0, 1.0) * n as f64).ceil() as usize).min(n)
            }
            _ => n,
        }
    }

    /// Rewrite this tick's range rates (one per measurement of `meas`, in its
    /// order) for the satellites [`Spoofer::apply`] rewrote, along the lines of
    /// sight to the spoofed position: ρ̇_i = e_i · v_s + ḃ_s + ε_i, with v_s and
    /// the extra drift from [`Spoofer::spoofed_velocity_enu`] added to the
    /// receiver's own drift `clock_drift_m_s`. Call after `apply`; draws like
    /// [`super::range_rates`]. Does nothing while inactive.
    #[allow(clippy::too_many_arguments)]
    pub fn apply_rates(
        &self,
        ctx: &SpoofContext,
        truth_vel_enu_m_s: &Vector3<f64>,
        dt_s: f64,
        clock_drift_m_s: f64,
        sigma_m_s: f64,
        meas: &[Measurement],
        rates: &mut [f64],
        rng: &mut Rng,
    ) {
        if !self.active(ctx.step) {
            return;
        }
        let (p_enu, _) = self.spoofed_enu_m(ctx);
        let (v_enu, extra_drift) = self.spoofed_velocity_enu(ctx, truth_vel_enu_m_s, dt_s);
        let p = self.frame.enu_to_ecef(&p_enu);
        let v = self.frame.rotate_to_ecef(&v_enu);
        let drift = clock_drift_m_s + extra_drift;
        let mut spare: Option<f64> = None;
        let n = self.spoofed_count(meas.len());
        for (m, r) in meas.iter().zip(rates.iter_mut()).take(n) {
            let noise = if sigma_m_s > 0.0 {
                match spare.take() {
                    Some(z) => sigma_m_s * z,
                    None => {
                        let (z0, z1) = gaussian_pair(rng);
                        spare = Some(z1);
                        sigma_m_s * z0
                    }
                }
            } else {
                0.0
            };
            *r = super::line_of_sight(&p, &m.sat.pos_ecef_m).dot(&v) + drift + noise;
        }
    }

    /// Rewrite this tick's pseudoranges in place (eq 14 plus code noise σ).
    /// Call it every tick: when inactive it leaves `meas` untouched and only
    /// records what `replay` needs. (`&mut Vec` is the agreed contract: an
    /// attack may add or drop satellites.)
    #[allow(clippy::ptr_arg)]
    pub fn apply(&mut self, ctx: &SpoofContext, meas: &mut Vec<Measurement>, rng: &mut Rng) {
        if !self.observe(ctx) {
            return;
        }
        let (p_enu, extra_clock_m) = self.spoofed_enu_m(ctx);
        let p_ecef = self.frame.enu_to_ecef(&p_enu);
        let b = ctx.clock_bias_m + extra_clock_m;
        let spoofed = self.spoofed_count(meas.len());
        let mut spare: Option<f64> = None;
        for m in meas.iter_mut().take(spoofed) {
            let noise_m = if ctx.sigma_m > 0.0 {
                match spare.take() {
                    Some(z) => ctx.sigma_m * z,
                    None => {
                        let (z0, z1) = gaussian_pair(rng);
                        spare = Some(z1);
                        ctx.sigma_m * z0
                    }
                }
            } else {
                0.0
            };
            m.pseudorange_m = (p_ecef - m.sat.pos_ecef_m).norm() + b + noise_m; // eq 14
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for k in AttackKind::ALL {
            assert_eq!(k.name().parse::<AttackKind>().unwrap(), k);
            assert_eq!(
                <AttackKind as clap::ValueEnum>::from_str(k.name(), false).unwrap(),
                k
            );
            assert_eq!(k.to_string(), k.name());
        }
        assert!("Drift".parse::<AttackKind>().is_err());
        let k: AttackKind = toml::from_str::<toml::Value>("k = \"time-push\"")
            .unwrap()
            .get("k")
            .unwrap()
            .clone()
            .try_into()
            .unwrap();
        assert_eq!(k, AttackKind::TimePush);
        assert_eq!("ramp".parse::<AttackKind>().unwrap(), AttackKind::Ramp);
        assert!(AttackKind::ALL.contains(&AttackKind::Ramp));
        // The refusal lists every attack (a completeness check of the
        // hand-written list, not a test of its wording).
        let listed = UnknownAttack("x".into()).to_string();
        for k in AttackKind::ALL {
            assert!(
                listed.contains(&format!(" {},", k.name()))
                    || listed.contains(&format!(" {})", k.name())),
                "{k} missing from {listed}"
            );
        }
    }

    #[test]
    fn params_defaults_and_validation() {
        let p: AttackParams =
            toml::from_str("onset_step = 10\nduration_steps = 5\ntarget_enu_m = [1.0, 2.0, 3.0]")
                .unwrap();
        assert_eq!(p.onset_step, 10);
        assert_eq!(p.replay_delay_s, 2.0);
        p.validate().unwrap();
        assert!(toml::from_str::<AttackParams>("onset = 3").is_err());
        let bad = AttackParams {
            partial_fraction: 0.0,
            ..AttackParams::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "attack.partial_fraction");
        let bad = AttackParams {
            end_step: Some(100),
            ..AttackParams::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "attack.end_step");
        assert_eq!(p.ramp_accel_m_s2, 0.05, "ramp_accel_m_s2 is optional");
        for a in [0.0, -0.05, f64::NAN, f64::INFINITY] {
            let bad = AttackParams {
                ramp_accel_m_s2: a,
                ..AttackParams::default()
            };
            assert_eq!(
                bad.validate().unwrap_err().field,
                "attack.ramp_accel_m_s2",
                "{a}"
            );
        }
        for a in [0.02, 0.05, 0.1] {
            let p: AttackParams = toml::from_str(&format!("ramp_accel_m_s2 = {a}")).unwrap();
            assert_eq!(p.ramp_accel_m_s2, a);
            p.validate().unwrap();
        }
    }

    /// The velocity-consistent Doppler: over each tick, the spoofed position's
    /// displacement is the mean of the spoofed velocities at its two ends
    /// (exactly, but for the smoothstep's curvature).
    #[test]
    fn the_spoofed_velocity_is_the_rate_of_the_spoofed_position() {
        let f = LocalFrame::new(crate::geo::Geodetic::from_deg(52.0, 0.0, 0.0));
        let v_true = Vector3::new(2.0, -1.0, 0.5);
        let dt = 0.2;
        for kind in [
            AttackKind::Drift,
            AttackKind::Jump,
            AttackKind::ConstVelocity,
            AttackKind::Ramp,
            AttackKind::SmoothDrift,
            AttackKind::Altitude,
            AttackKind::TimePush,
            AttackKind::Replay,
            AttackKind::Partial,
        ] {
            let params = AttackParams {
                onset_step: 5,
                duration_steps: 50,
                ..AttackParams::default()
            };
            let mut sp = Spoofer::new(kind, &params, &f);
            let mut rng = crate::rng::seeded(1);
            let mut meas = Vec::new();
            let mut prev: Option<(Vector3<f64>, Vector3<f64>)> = None;
            for step in 0..40u32 {
                let t_s = f64::from(step) * dt;
                let ctx = SpoofContext {
                    step,
                    t_s,
                    truth_enu_m: Vector3::new(10.0, 20.0, 30.0) + v_true * t_s,
                    clock_bias_m: 0.0,
                    sigma_m: 1.0,
                };
                sp.apply(&ctx, &mut meas, &mut rng);
                let p = sp.spoofed_enu_m(&ctx).0;
                let (v, _) = sp.spoofed_velocity_enu(&ctx, &v_true, dt);
                if !sp.active(step) {
                    assert_eq!(v, v_true, "{kind:?} before the onset");
                }
                // From the tick after the onset (the onset tick's offset is 0 and
                // the first step of α is a kink) and a jump's offset step aside.
                if let Some((p0, v0)) = prev
                    && step > params.onset_step
                    && kind != AttackKind::Jump
                {
                    let mean = (p - p0) / dt;
                    let tol = if kind == AttackKind::SmoothDrift {
                        0.05
                    } else {
                        1e-9
                    };
                    // Replay's velocity is the recorded tick's displacement rate
                    // (the tick ending τ ago): compare it with this tick's as is.
                    let ends = if kind == AttackKind::Replay {
                        v
                    } else {
                        0.5 * (v0 + v)
                    };
                    assert!(
                        (mean - ends).norm() < tol * (1.0 + mean.norm()),
                        "{kind:?} step {step}: displacement rate {mean:?}, spoofed velocity {ends:?}"
                    );
                }
                prev = Some((p, v));
            }
        }
    }

    /// Drive a spoofer through `steps` ticks (dt = 0.2 s, no satellites) and
    /// return the encoded offset P_spoof − P of each.
    fn offsets(
        kind: AttackKind,
        params: &AttackParams,
        steps: u32,
    ) -> Vec<(u32, f64, Vector3<f64>)> {
        let f = LocalFrame::new(crate::geo::Geodetic::from_deg(52.0, 0.0, 0.0));
        let mut s = Spoofer::new(kind, params, &f);
        let mut rng = crate::rng::seeded(1);
        let mut meas = Vec::new();
        let truth = Vector3::new(100.0, -50.0, 30.0);
        (0..steps)
            .map(|step| {
                let ctx = SpoofContext {
                    step,
                    t_s: f64::from(step) * 0.2,
                    truth_enu_m: truth + Vector3::new(2.0, 1.0, 0.0) * f64::from(step),
                    clock_bias_m: 3000.0,
                    sigma_m: 1.0,
                };
                s.apply(&ctx, &mut meas, &mut rng);
                (step, ctx.t_s, s.spoofed_enu_m(&ctx).0 - ctx.truth_enu_m)
            })
            .collect()
    }

    #[test]
    fn ramp_offset_is_half_a_t_squared_along_the_const_velocity_direction() {
        let p = AttackParams {
            onset_step: 10,
            velocity_enu_m_s: [3.0, 4.0, 0.0],
            ramp_accel_m_s2: 0.1,
            ..AttackParams::default()
        };
        let u = Vector3::new(0.6, 0.8, 0.0);
        assert!((p.drag_direction_enu() - u).norm() < 1e-15);
        let t0_s = 2.0;
        for (step, t_s, off) in offsets(AttackKind::Ramp, &p, 80) {
            let want = if step < 10 {
                Vector3::zeros()
            } else {
                u * (0.5 * 0.1 * (t_s - t0_s) * (t_s - t0_s))
            };
            assert!(
                (off - want).norm() <= 1e-12 * (1.0 + want.norm()),
                "step {step}: {off:?} vs {want:?}"
            );
        }
        // A few times by hand: τ = 0, 1, 10 s → ½·0.1·τ² = 0, 0.05, 5 m.
        let o = offsets(AttackKind::Ramp, &p, 61);
        assert_eq!(o[9].2, Vector3::zeros(), "before the onset");
        assert_eq!(o[10].2, Vector3::zeros(), "at the onset");
        assert!((o[15].2 - u * 0.05).norm() < 1e-12);
        assert!((o[60].2 - Vector3::new(3.0, 4.0, 0.0)).norm() < 1e-12);
        // The same direction as the const-velocity drag.
        let cv = offsets(AttackKind::ConstVelocity, &p, 61);
        assert!(cv[60].2.normalize().dot(&o[60].2.normalize()) > 1.0 - 1e-12);
    }

    #[test]
    fn ramp_direction_falls_back_to_east_for_a_zero_drag_velocity() {
        let p = AttackParams {
            velocity_enu_m_s: [0.0, 0.0, 0.0],
            ..AttackParams::default()
        };
        assert_eq!(p.drag_direction_enu(), Vector3::x());
        let o = offsets(AttackKind::Ramp, &AttackParams { onset_step: 0, ..p }, 11);
        assert!((o[10].2 - Vector3::new(0.5 * 0.05 * 4.0, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn alpha_schedule_is_eq_13() {
        let f = LocalFrame::new(crate::geo::Geodetic::from_deg(52.0, 0.0, 0.0));
        let s = Spoofer::new(AttackKind::Drift, &AttackParams::default(), &f);
        assert_eq!(s.alpha(99), 0.0);
        assert_eq!(s.alpha(100), 0.0);
        assert_eq!(s.alpha(125), 0.5);
        assert_eq!(s.alpha(150), 1.0);
        assert_eq!(s.alpha(400), 1.0);
        assert!(!s.active(99) && s.active(100) && s.active(499));
    }
}
