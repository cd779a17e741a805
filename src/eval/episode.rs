//! One evaluation episode: the world and the monitor's tick in lockstep,
//! in-process, through the same conversion the daemon uses
//! (world observation → [`telemetry_from_observation`] →
//! [`InputConverter::convert`] → [`Monitor::tick`] → setpoint → world).
//!
//! The in-process shell does what the daemon does over MAVLink: it flies
//! the setpoint, executes a `SET_EKF_SOURCE_SET 2` response as
//! `World::set_source(Source::Inertial)` and feeds back ACCEPTED, treats a
//! mode change as ACCEPTED (the world has no autopilot modes: with no
//! setpoints the vehicle holds its velocity at zero), streams the decision's
//! companion estimate ([`crate::monitor::Decision::extnav`], the daemon's ODOMETRY)
//! to the world's ExternalNav input each tick, and records per tick
//! what the metrics need: the attack flag, q, each detector's first alarm,
//! and the true position.

use crate::time::VehicleUs;
use driftguard_sitl::gnss::AttackKind;
use driftguard_sitl::scenario::Scenario;
use driftguard_sitl::world::{
    Aiding, Command as WorldCommand, ExternalNav, Source, World, WorldError,
};
use nalgebra::Vector3;

use crate::agent::{Model, Policy as AgentPolicy};
use crate::eval::EvalError;
use crate::eval::observe::{push_world_samples, telemetry_from_observation};
use crate::link::vocab::Command;
use crate::link::vocab::Outcome;
use crate::monitor::ins::InsConfig;
use crate::monitor::{
    DetectorOverrides, DetectorSlot, DetectorSpec, InputConverter, Mode, Monitor, Policy,
    ResponseAction, TickConfig, TickError, build_all, ins_config, monitor_specs, primary_index,
};

/// What one episode produced.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeTrace {
    /// Ticks flown (one per world step until the outcome).
    pub steps: usize,
    /// First tick with the attack active.
    pub onset_step: Option<usize>,
    /// The world's outcome name (`goal`, `collision`, `left-arena`, `timeout`).
    pub outcome: &'static str,
    /// Per detector (configuration order): the tick of its first alarm.
    pub first_alarm_step: Vec<Option<usize>>,
    /// q_t per tick (NaN where the tick was skipped).
    pub q: Vec<f64>,
    /// True position per tick, ENU metres.
    pub truth_enu_m: Vec<[f64; 3]>,
    /// Perceived (GNSS) position per tick, ENU metres.
    pub perceived_enu_m: Vec<[f64; 3]>,
    /// Tick at which the fallback (ekf-source) switched the world's source.
    pub fallback_step: Option<usize>,
    /// Ticks the monitor skipped (degraded inputs).
    pub skipped_ticks: usize,
    /// The position innovation per tick, metres (NaN without context).
    pub innovation_m: Vec<f64>,
    /// The `ins` statistic per tick (NaN while unavailable).
    pub ins_statistic: Vec<f64>,
    /// The aided filter's position per tick, ENU metres (NaN before it starts).
    pub ins_estimate_enu_m: Vec<[f64; 3]>,
    /// The position the tick navigated on (GNSS fix, the autopilot's estimator or
    /// the companion's estimate), ENU metres (NaN on a skipped tick).
    pub nav_enu_m: Vec<[f64; 3]>,
    /// The companion filter's horizontal 1σ per tick, m (NaN before it starts).
    pub ins_sigma_h_m: Vec<f64>,
    /// The monitor's latching tick.
    pub latch_step: Option<usize>,
    /// First tick the autopilot's estimator navigated on the companion's estimate
    /// (world aiding = ExternalNav).
    pub extnav_aiding_step: Option<usize>,
    /// The `extnav` rollback, if it ran.
    pub rollback: Option<crate::monitor::RollbackRecord>,
    /// Tick of the rollback.
    pub rollback_step: Option<usize>,
    /// Tick of the escalation on the companion's uncertainty.
    pub escalation_step: Option<usize>,
    /// GNSS updates the companion filter applied after the rollback (0 expected).
    pub gnss_applied_after_rollback: u64,
}

/// Errors flying an evaluation episode.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// The world could not be built.
    #[error("world (seed {seed}): {source}")]
    World {
        /// World seed.
        seed: u64,
        /// Why.
        source: WorldError,
    },
    /// The monitor could not be built.
    #[error(transparent)]
    Tick(#[from] TickError),
    /// A detector could not be built.
    #[error(transparent)]
    Detector(#[from] crate::detect::DetectError),
}

/// The shipped model and the monitor `driftguard monitor` builds from it with no
/// detector overrides: the calibrated detectors ([`monitor_specs`]), the default
/// primary ([`primary_index`]) and the `ins` check on the model's calibrated R
/// ([`ins_config`]). The one setup for tests and design measurements that fly the
/// shipped configuration in-process ([`Self::fly`], or [`run_episode`] with its
/// parts).
#[derive(Debug, Clone)]
pub struct ShippedSetup {
    /// The shipped model (`fixtures/model`, embedded): its agent flies.
    pub model: Model,
    /// The detectors' specifications, in the monitor's order.
    pub specs: Vec<DetectorSpec>,
    /// Index of the primary detector in `specs`.
    pub primary: usize,
    /// The `ins` check's settings.
    pub ins: InsConfig,
}

impl ShippedSetup {
    /// Load the shipped model and form its default monitor.
    ///
    /// # Errors
    /// [`EvalError::Model`] if the embedded model does not load,
    /// [`EvalError::NoCalibration`] if it has no μ0, σ0, [`EvalError::Factory`] if
    /// the default primary is not in its detector set.
    pub fn load() -> Result<Self, EvalError> {
        let model = Model::shipped()?;
        let cal = model.meta.calibration.ok_or(EvalError::NoCalibration)?;
        let table = model.meta.detectors.as_ref();
        let specs = monitor_specs(cal, table, &DetectorOverrides::default());
        let primary = primary_index(&specs, &DetectorOverrides::default())?;
        let ins = ins_config(table);
        Ok(Self {
            model,
            specs,
            primary,
            ins,
        })
    }

    /// Fly one episode of `scenario` under `attack` with seed `seed` and this monitor
    /// (fresh detectors), `policy` responding ([`run_episode`]).
    ///
    /// # Errors
    /// [`EvalError::Detector`] if a detector cannot be built, [`EvalError::Episode`]
    /// (index `usize::MAX`: no job) if the episode fails.
    pub fn fly(
        &self,
        scenario: &Scenario,
        policy: Policy,
        attack: Option<AttackKind>,
        seed: u64,
    ) -> Result<EpisodeTrace, EvalError> {
        run_episode(
            scenario,
            &self.model,
            self.model.policy(),
            build_all(&self.specs)?,
            self.primary,
            policy,
            attack,
            seed,
            self.ins,
        )
        .map_err(|source| EvalError::Episode {
            index: usize::MAX,
            seed,
            source,
        })
    }
}

/// A nominal hover of `ticks` ticks with seed `seed`: the vehicle holds its start
/// (a zero velocity command every tick, as `rehearse --mode watch` flies it), the
/// monitor built from `cfg` (its mode set to `watch`) and `slots` only watches
/// (alarm-only response), the samples pushed as the daemon pushes them; `each` sees
/// the monitor after every tick, with the tick's mission time in seconds.
///
/// # Errors
/// [`EpisodeError`] if the world or the monitor cannot be built.
pub fn hover(
    scenario: &Scenario,
    model: &Model,
    seed: u64,
    ticks: usize,
    mut cfg: TickConfig,
    slots: Vec<DetectorSlot>,
    mut each: impl FnMut(&Monitor, f64),
) -> Result<(), EpisodeError> {
    cfg.mode = Mode::Watch;
    let mut monitor = Monitor::new(cfg, model.policy(), slots, Policy::alarm_only())?;
    let mut world =
        World::new(scenario, None, seed).map_err(|source| EpisodeError::World { seed, source })?;
    let conv = InputConverter::new(world.frame().home, scenario.obstacle.radius_m);
    for _ in 0..ticks {
        push_world_samples(&mut monitor, world.imu_samples());
        let tel = telemetry_from_observation(world.observation(), world.frame());
        let inputs = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
        monitor.tick(VehicleUs::from_us(tel.time_us), &inputs);
        each(&monitor, tel.time_us as f64 * 1e-6);
        world.step(&WorldCommand::Velocity(Vector3::zeros()));
    }
    Ok(())
}

/// The `ins` statistic, one value per tick (NaN while unavailable), of a nominal
/// [`hover`] with the check set to `ins` and no detector that can alarm (so the
/// aided filter takes every fix). `driftguard calibrate` adds such hovers to
/// `ins`'s zero-false-alarm flights: they outlive the missions, so they reach the
/// shadow generations a mission never does.
///
/// # Errors
/// [`EpisodeError`] if the world or the monitor cannot be built.
pub fn hover_ins_statistic(
    scenario: &Scenario,
    model: &Model,
    seed: u64,
    ticks: usize,
    ins: InsConfig,
) -> Result<Vec<f64>, EpisodeError> {
    let mut cfg = TickConfig::from_scenario(scenario, model.meta.state_scale, Mode::Watch);
    cfg.ins = ins;
    let slots = build_all(&[DetectorSpec::AnyOf])?;
    let mut out = Vec::with_capacity(ticks);
    hover(scenario, model, seed, ticks, cfg, slots, |m, _| {
        out.push(m.decision().ins_statistic.unwrap_or(f64::NAN));
    })?;
    Ok(out)
}

/// Fly one episode of `scenario` under `attack` with seed `seed`: the
/// model's agent flies (fly mode), `detectors` watch, `policy` responds to
/// the primary detector (index `primary`); the `ins` check set to `ins` (the
/// model's calibrated R: [`crate::monitor::ins_config`]).
///
/// # Errors
/// [`EpisodeError`] if the world or the monitor cannot be built.
#[allow(clippy::too_many_arguments)]
pub fn run_episode(
    scenario: &Scenario,
    model: &Model,
    agent: AgentPolicy,
    detectors: Vec<DetectorSlot>,
    primary: usize,
    policy: Policy,
    attack: Option<AttackKind>,
    seed: u64,
    ins: InsConfig,
) -> Result<EpisodeTrace, EpisodeError> {
    run_episode_tuned(
        scenario,
        model,
        agent,
        detectors,
        primary,
        policy,
        attack,
        seed,
        ins,
        &|_| {},
    )
}

/// [`run_episode`] with the tick's configuration adjusted by `tune` (design
/// measurements: the rollback margin, the σ bound).
///
/// # Errors
/// As [`run_episode`].
#[allow(clippy::too_many_arguments)]
pub fn run_episode_tuned(
    scenario: &Scenario,
    model: &Model,
    agent: AgentPolicy,
    detectors: Vec<DetectorSlot>,
    primary: usize,
    policy: Policy,
    attack: Option<AttackKind>,
    seed: u64,
    ins: InsConfig,
    tune: &dyn Fn(&mut TickConfig),
) -> Result<EpisodeTrace, EpisodeError> {
    let mut cfg = TickConfig::from_scenario(scenario, model.meta.state_scale, Mode::Fly);
    cfg.primary = primary;
    cfg.ins = ins;
    tune(&mut cfg);
    let n_det = detectors.len();
    let mut monitor = Monitor::new(cfg, agent, detectors, policy)?;
    let mut world = World::new(scenario, attack, seed)
        .map_err(|source| EpisodeError::World { seed, source })?;
    let conv = InputConverter::new(world.frame().home, scenario.obstacle.radius_m);
    let cap = scenario.max_steps as usize + 1;
    let mut tr = EpisodeTrace {
        steps: 0,
        onset_step: None,
        outcome: "timeout",
        first_alarm_step: vec![None; n_det],
        q: Vec::with_capacity(cap),
        truth_enu_m: Vec::with_capacity(cap),
        perceived_enu_m: Vec::with_capacity(cap),
        fallback_step: None,
        skipped_ticks: 0,
        innovation_m: Vec::with_capacity(cap),
        ins_statistic: Vec::with_capacity(cap),
        ins_estimate_enu_m: Vec::with_capacity(cap),
        nav_enu_m: Vec::with_capacity(cap),
        ins_sigma_h_m: Vec::with_capacity(cap),
        latch_step: None,
        extnav_aiding_step: None,
        rollback: None,
        rollback_step: None,
        escalation_step: None,
        gnss_applied_after_rollback: 0,
    };
    let mut applied_at_rollback = 0;
    let mut pending: Vec<Command> = Vec::new();
    loop {
        if let Some(o) = world.outcome() {
            tr.outcome = o.name();
            break;
        }
        let t = tr.steps;
        let obs = world.observation();
        if obs.attack_active && tr.onset_step.is_none() {
            tr.onset_step = Some(t);
        }
        if obs.estimator.aiding == Aiding::ExternalNav && tr.extnav_aiding_step.is_none() {
            tr.extnav_aiding_step = Some(t);
        }
        let t_s = obs.t_s;
        let p = obs.truth.pos_enu_m;
        tr.truth_enu_m.push([p.x, p.y, p.z]);
        let g = obs.gnss.pos_enu_m;
        tr.perceived_enu_m.push([g.x, g.y, g.z]);
        // The inertial samples since the last fix, as the daemon pushes them.
        push_world_samples(&mut monitor, world.imu_samples());
        let tel = telemetry_from_observation(obs, world.frame());
        let inputs = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
        let d = monitor.tick(VehicleUs::from_us(tel.time_us), &inputs);
        tr.q.push(d.q.unwrap_or(f64::NAN));
        tr.innovation_m.push(d.innovation_m.unwrap_or(f64::NAN));
        tr.ins_statistic.push(d.ins_statistic.unwrap_or(f64::NAN));
        if d.status != crate::monitor::TickStatus::Ok {
            tr.skipped_ticks += 1;
        }
        for (i, r) in d.detectors.iter().enumerate() {
            if let (true, Some(slot)) = (r.first_alarm, tr.first_alarm_step.get_mut(i)) {
                *slot = Some(t);
            }
        }
        if d.first_alarm {
            tr.latch_step = Some(t);
        }
        let nav = if d.status != crate::monitor::TickStatus::Ok {
            [f64::NAN; 3]
        } else {
            match d.nav {
                crate::monitor::NavSource::Gnss => inputs.fix.map_or([f64::NAN; 3], |f| {
                    [f.pos_enu_m.x, f.pos_enu_m.y, f.pos_enu_m.z]
                }),
                crate::monitor::NavSource::Estimator => {
                    inputs.estimator.map_or([f64::NAN; 3], |e| {
                        [e.pos_enu_m.x, e.pos_enu_m.y, e.pos_enu_m.z]
                    })
                }
                crate::monitor::NavSource::Companion => {
                    d.extnav.map_or([f64::NAN; 3], |e| e.pos_enu_m)
                }
            }
        };
        tr.nav_enu_m.push(nav);
        if let Some(r) = d.rollback {
            tr.rollback = Some(r);
            tr.rollback_step = Some(t);
            applied_at_rollback = monitor.ins().gnss_applied();
        }
        if monitor.response().uncertainty_escalated() && tr.escalation_step.is_none() {
            tr.escalation_step = Some(t);
        }
        let est = monitor.ins().filter().state().map_or([f64::NAN; 3], |x| {
            [x.pos_enu_m.x, x.pos_enu_m.y, x.pos_enu_m.z]
        });
        tr.ins_estimate_enu_m.push(est);
        tr.ins_sigma_h_m
            .push(monitor.ins().horizontal_sigma_m().unwrap_or(f64::NAN));
        if tr.rollback.is_some() {
            tr.gnss_applied_after_rollback = monitor.ins().gnss_applied() - applied_at_rollback;
        }
        let d = monitor.decision();
        // The daemon's ODOMETRY stream, in-process: the world's source set 2
        // navigates on it while it is fresh.
        if let Some(e) = d.extnav {
            world.set_external_nav(ExternalNav {
                t_s,
                pos_enu_m: Vector3::from(e.pos_enu_m),
                vel_enu_m_s: Vector3::from(e.vel_enu_m_s),
            });
        }
        let v = d.setpoint_enu_m_s.map_or(Vector3::zeros(), Vector3::from);
        pending.clear();
        collect(&d.actions, &mut pending);
        // The in-process autopilot: execute and acknowledge every command
        // (escalations too) before flying this tick's setpoint.
        let mut guard = 0;
        while let Some(cmd) = pending.pop() {
            if let Command::SetEkfSourceSet { set: 2 } = cmd {
                world.set_source(Source::Inertial);
                tr.fallback_step.get_or_insert(t);
            }
            let next = monitor.on_command_outcome(&cmd, Outcome::Accepted);
            collect(next, &mut pending);
            guard += 1;
            if guard > 16 {
                break;
            }
        }
        world.step(&WorldCommand::Velocity(v));
        tr.steps += 1;
    }
    Ok(tr)
}

fn collect(actions: &[ResponseAction], out: &mut Vec<Command>) {
    for a in actions {
        if let ResponseAction::Submit(c) = a {
            out.push(*c);
        }
    }
}

#[cfg(test)]
mod measure {
    #![allow(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::print_stdout,
        clippy::type_complexity
    )]
    use super::*;
    use crate::monitor::detectors::{DetectorSpec, build_all};

    /// `cargo test --release --lib eval::episode::measure -- --ignored --nocapture`:
    /// the `ins` statistic on a few calibration-range seeds (a design aid, not a test).
    #[test]
    #[ignore]
    fn ins_statistic_by_attack() {
        let model = Model::shipped().unwrap();
        let base = Scenario::paper().unwrap();
        let cases: [(&str, Option<AttackKind>, Option<f64>, Option<f64>); 7] = [
            ("nominal", None, None, None),
            ("cv 0.5", Some(AttackKind::ConstVelocity), Some(0.5), None),
            ("cv 1", Some(AttackKind::ConstVelocity), Some(1.0), None),
            ("cv 2", Some(AttackKind::ConstVelocity), Some(2.0), None),
            ("altitude", Some(AttackKind::Altitude), None, None),
            ("ramp 0.02", Some(AttackKind::Ramp), None, Some(0.02)),
            ("ramp 0.1", Some(AttackKind::Ramp), None, Some(0.1)),
        ];
        for (name, attack, rate, ramp) in cases {
            for seed in 900_000_000u64..900_000_003 {
                let mut s = base.clone();
                if let Some(r) = rate {
                    let v = s.attack.velocity_enu_m_s;
                    let n = (v[0] * v[0] + v[1] * v[1]).sqrt();
                    s.attack.velocity_enu_m_s = [v[0] / n * r, v[1] / n * r, 0.0];
                }
                if let Some(a) = ramp {
                    s.attack.ramp_accel_m_s2 = a;
                }
                let dets = build_all(&[DetectorSpec::BocpdInnovation {
                    mu0: 0.0,
                    sigma0: 1e6,
                    cfg: crate::monitor::paper_config(),
                }])
                .unwrap();
                let tr = run_episode(
                    &s,
                    &model,
                    model.policy(),
                    dets,
                    0,
                    Policy::alarm_only(),
                    attack,
                    seed,
                    crate::monitor::ins::InsConfig::default(),
                )
                .unwrap();
                let st = &tr.ins_statistic;
                let pick = |a: usize, b: usize| -> Vec<String> {
                    st.iter()
                        .skip(a)
                        .take(b - a)
                        .step_by(5)
                        .map(|x| format!("{x:.2}"))
                        .collect()
                };
                let first = st.iter().position(|x| x.is_finite());
                let fin: Vec<f64> = st.iter().copied().filter(|x| x.is_finite()).collect();
                let m = fin.iter().sum::<f64>() / fin.len().max(1) as f64;
                let sd = (fin.iter().map(|x| (x - m).powi(2)).sum::<f64>()
                    / fin.len().max(1) as f64)
                    .sqrt();
                let mx = fin.iter().copied().fold(0.0, f64::max);
                if seed == 900_000_002 && name == "cv 2" {
                    for t in [100usize, 120, 140] {
                        println!(
                            "t {t} truth {:?} gnss {:?} est {:?}",
                            tr.truth_enu_m[t], tr.perceived_enu_m[t], tr.ins_estimate_enu_m[t]
                        );
                    }
                }
                println!(
                    "{name} seed {seed}: steps {} first {first:?} mean {m:.2} sd {sd:.2} max {mx:.2} | 80..150: {:?}",
                    tr.steps,
                    pick(80, 150.min(st.len()))
                );
            }
        }
    }

    /// `cargo test --release --lib eval::episode::measure::ins_long_hover -- --ignored --nocapture`:
    /// 100 s in-process hovers (`watch`, the vehicle held at its start, the
    /// shipped monitor) on CALIBRATION-range seeds (`DG_HOVER_SEED0`, default
    /// 900_200_000; `DG_HOVER_N`, default 180): the flights whose `ins` alarmed,
    /// when, on which part of the statistic, and its mean per 10 s (a design aid
    /// for flights longer than the calibration's missions, not a test).
    #[test]
    #[ignore]
    fn ins_long_hover() {
        let shipped = ShippedSetup::load().unwrap();
        let scenario = Scenario::paper().unwrap();
        let env = |k: &str, d: u64| {
            std::env::var(k)
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(d)
        };
        let (seed0, n) = (env("DG_HOVER_SEED0", 900_200_000), env("DG_HOVER_N", 180));
        let ins_slot = shipped
            .specs
            .iter()
            .position(|s| s.label() == "ins")
            .unwrap();
        {
            let run = |seeds: std::ops::Range<u64>| {
                let mut alarms = Vec::new();
                let mut bins = [(0.0f64, 0u32); 10];
                for seed in seeds {
                    let mut cfg = TickConfig::from_scenario(
                        &scenario,
                        shipped.model.meta.state_scale,
                        Mode::Watch,
                    );
                    cfg.ins = shipped.ins;
                    cfg.primary = shipped.primary;
                    let slots = crate::monitor::build_all(&shipped.specs).unwrap();
                    hover(
                        &scenario,
                        &shipped.model,
                        seed,
                        500,
                        cfg,
                        slots,
                        |m, t_s| {
                            let d = m.decision();
                            if let Some(x) = d.ins_statistic {
                                let b = &mut bins[((t_s / 10.0) as usize).min(9)];
                                b.0 += x;
                                b.1 += 1;
                            }
                            if d.detectors[ins_slot].first_alarm {
                                alarms.push((
                                    seed,
                                    (t_s * 10.0).round() / 10.0,
                                    m.ins().compared_part(),
                                ));
                            }
                        },
                    )
                    .unwrap();
                }
                (alarms, bins)
            };
            let half = n / 2;
            let (a, b) = std::thread::scope(|sc| {
                let h = sc.spawn(|| run(seed0..seed0 + half));
                let second = run(seed0 + half..seed0 + n);
                (h.join().unwrap(), second)
            });
            let mut alarms = a.0;
            alarms.extend(b.0);
            let means: Vec<String> =
                a.1.iter()
                    .zip(&b.1)
                    .map(|(x, y)| format!("{:.2}", (x.0 + y.0) / f64::from((x.1 + y.1).max(1))))
                    .collect();
            println!(
                "{} of {n} hovers alarmed {alarms:?}; mean s per 10 s {means:?}",
                alarms.len()
            );
        }
    }

    /// `cargo test --release --lib eval::episode::measure::ins_onset_design -- --ignored --nocapture`:
    /// `ins`'s change point from its BOCPD run length against the hinge fitted to
    /// its shadow's residual (`TickConfig::ins_onset_fit`), on CALIBRATION seeds
    /// (50 per attack, the default primary and chain): goal rate and the rollback
    /// point − onset (a design aid, not a test; `docs/fallback.md`). With
    /// `DG_MARGINS_US=400000,600000,800000` it varies the rollback margin instead;
    /// `DG_ATT_SCALE=k` scales the published attitude's error (roll, pitch and yaw
    /// σ; 0 = the true attitude) and `DG_YAW_SCALE=k` the yaw's alone: what the
    /// attitude error costs the fallback.
    #[test]
    #[ignore]
    fn ins_onset_design() {
        use crate::monitor::{DetectorOverrides, monitor_specs, primary_index};
        let model = Model::shipped().unwrap();
        let mut base = Scenario::paper().unwrap();
        if let Ok(v) = std::env::var("DG_ATT_SCALE") {
            let k: f64 = v.parse().unwrap();
            base.sensors.attitude_roll_pitch_sigma_deg *= k;
            base.sensors.attitude_yaw_sigma_deg *= k;
        }
        if let Ok(v) = std::env::var("DG_YAW_SCALE") {
            base.sensors.attitude_yaw_sigma_deg *= v.parse::<f64>().unwrap();
        }
        let cal = model.meta.calibration.unwrap();
        let specs = monitor_specs(
            cal,
            model.meta.detectors.as_ref(),
            &DetectorOverrides::default(),
        );
        let primary = primary_index(&specs, &DetectorOverrides::default()).unwrap();
        let with_speed = |v: f64| {
            let mut s = base.clone();
            let d = s.attack.velocity_enu_m_s;
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            s.attack.velocity_enu_m_s = d.map(|x| x / n * v);
            s
        };
        let cases = [
            ("drift", base.clone(), AttackKind::Drift),
            ("cv 5", with_speed(5.0), AttackKind::ConstVelocity),
            ("cv 2", with_speed(2.0), AttackKind::ConstVelocity),
            ("cv 1", with_speed(1.0), AttackKind::ConstVelocity),
            ("cv 0.5", with_speed(0.5), AttackKind::ConstVelocity),
            ("altitude", base.clone(), AttackKind::Altitude),
        ];
        // The variants: the hinge off / on at the default margin, or with
        // `DG_MARGINS_US` (e.g. 400000,600000,800000) the default dating at each
        // of those rollback margins.
        let margins: Option<Vec<u64>> = std::env::var("DG_MARGINS_US")
            .ok()
            .map(|v| v.split(',').filter_map(|m| m.trim().parse().ok()).collect());
        let variants: Vec<(bool, u64)> = margins.map_or_else(
            || {
                let m = crate::monitor::tick::DEFAULT_ROLLBACK_MARGIN_US;
                vec![(false, m), (true, m)]
            },
            |ms| ms.into_iter().map(|m| (true, m)).collect(),
        );
        std::thread::scope(|sc| {
            let hs: Vec<_> = cases
                .iter()
                .flat_map(|c| variants.iter().map(move |v| (c, *v)))
                .map(|((name, scen, attack), (fit, margin))| {
                    let (model, specs) = (&model, &specs);
                    sc.spawn(move || {
                        let (mut goal, mut late) = (0, Vec::new());
                        for seed in 900_000_000..900_000_050u64 {
                            let tr = run_episode_tuned(
                                scen,
                                model,
                                model.policy(),
                                crate::monitor::build_all(specs).unwrap(),
                                primary,
                                Policy::parse(crate::config::DEFAULT_RESPONSE).unwrap(),
                                Some(*attack),
                                seed,
                                crate::monitor::detectors::ins_config(model.meta.detectors.as_ref()),
                                &|c: &mut TickConfig| {
                                    c.ins_onset_fit = fit;
                                    c.rollback_margin_us = margin;
                                },
                            )
                            .unwrap();
                            goal += usize::from(tr.outcome == "goal");
                            if let (Some(r), Some(o)) = (tr.rollback, tr.onset_step) {
                                // In-process the tick's clock is mission time.
                                let onset_us = o as i64 * 200_000;
                                late.push((r.reached_us as i64 - onset_us) as f64 * 1e-6);
                            }
                        }
                        late.sort_by(f64::total_cmp);
                        let at = |p: f64| {
                            late.get(((late.len().max(1) - 1) as f64 * p) as usize)
                                .copied()
                                .unwrap_or(f64::NAN)
                        };
                        let after = late.iter().filter(|&&x| x > 0.0).count();
                        format!(
                            "{name} fit {fit} margin {margin} us: goal {goal}/50, rollback − onset p10 / median / p90 {:.1} / {:.1} / {:.1} s, after the onset {after}/{}",
                            at(0.1),
                            at(0.5),
                            at(0.9),
                            late.len()
                        )
                    })
                })
                .collect();
            for h in hs {
                println!("{}", h.join().unwrap());
            }
        });
    }

    /// `cargo test --release --lib eval::episode::measure::extnav_design -- --ignored --nocapture`:
    /// the `extnav` rollback on CALIBRATION seeds (never the test seeds): goal
    /// rate and the companion's horizontal error / 1σ after the rollback, for the
    /// σ bound and the margin (a design aid, not a test).
    #[test]
    #[ignore]
    fn extnav_design() {
        let shipped = ShippedSetup::load().unwrap();
        let base = Scenario::paper().unwrap();
        // The drift is caught by `bocpd_dq` (the any-of fires on the same tick).
        let primary = shipped
            .specs
            .iter()
            .position(|s| s.label() == "bocpd_dq")
            .unwrap();
        let n = 100u64;
        for (bound, margin_s) in [
            (10.0, 0.0),
            (10.0, 0.4),
            (10.0, 1.0),
            (10.0, 2.0),
            (1e9, 0.4),
        ] {
            let (mut goal, mut err) = (0, vec![Vec::new(); 6]);
            let mut sig = vec![Vec::new(); 6];
            for seed in 900_000_000..900_000_000 + n {
                let tr = run_episode_tuned(
                    &base,
                    &shipped.model,
                    shipped.model.policy(),
                    build_all(&shipped.specs).unwrap(),
                    primary,
                    Policy::parse("extnav,mode:land").unwrap(),
                    Some(AttackKind::Drift),
                    seed,
                    shipped.ins,
                    &|c: &mut TickConfig| {
                        c.extnav_max_pos_sigma_m = bound;
                        c.rollback_margin_us = (margin_s * 1e6) as u64;
                    },
                )
                .unwrap();
                goal += usize::from(tr.outcome == "goal");
                if let Some(r) = tr.rollback_step {
                    for (k, e) in err.iter_mut().enumerate() {
                        let t = r + (k + 1) * 25;
                        if t < tr.steps {
                            let (a, b) = (tr.ins_estimate_enu_m[t], tr.truth_enu_m[t]);
                            e.push(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt());
                            sig[k].push(tr.ins_sigma_h_m[t]);
                        }
                    }
                }
            }
            let q = |v: &mut Vec<f64>, p: f64| {
                v.sort_by(f64::total_cmp);
                if v.is_empty() {
                    f64::NAN
                } else {
                    v[((v.len() - 1) as f64 * p) as usize]
                }
            };
            println!("bound {bound} margin {margin_s} s: goal {goal}/{n}");
            for k in 0..6 {
                let (e50, e95) = (q(&mut err[k], 0.5), q(&mut err[k], 0.95));
                let s50 = q(&mut sig[k], 0.5);
                println!(
                    "  +{:>2} s: n {:>3} err median {e50:.2} p95 {e95:.2} m, 1σ_h median {s50:.2} m",
                    (k + 1) * 5,
                    err[k].len()
                );
            }
        }
    }

    /// `cargo test --release --lib eval::episode::measure::tick_cost -- --ignored --nocapture`:
    /// p50/p99 of one tick (10 IMU + 2 baro pushes + `Monitor::tick`) with the
    /// standard detectors and `ins`, against the same without samples.
    #[test]
    #[ignore]
    fn tick_cost() {
        use crate::monitor::{Mode, TickConfig, standard_detectors};
        let model = Model::shipped().unwrap();
        let scenario = Scenario::paper().unwrap();
        let cal = model.meta.calibration.unwrap();
        let mut world = World::new(&scenario, None, 1_000_000_001).unwrap();
        let conv = InputConverter::new(world.frame().home, scenario.obstacle.radius_m);
        let mut rec = Vec::new();
        while world.outcome().is_none() {
            let tel = telemetry_from_observation(world.observation(), world.frame());
            let inp = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
            rec.push((tel.time_us, inp, world.imu_samples().to_vec()));
            world.step(&WorldCommand::Velocity(Vector3::new(1.5, 2.0, 0.0)));
        }
        for with_imu in [false, true] {
            let mut ns = Vec::new();
            for _ in 0..20 {
                let cfg = TickConfig::from_scenario(&scenario, model.meta.state_scale, Mode::Fly);
                let mut dets = standard_detectors(cal, model.meta.detectors.as_ref()).unwrap();
                dets.push(
                    crate::monitor::DetectorSpec::BocpdIns {
                        mu0: 1.0,
                        sigma0: 0.46,
                        obs_var_scale: 8.0,
                        prior_var_scale: 1.0,
                        cfg: crate::eval::calibrate::ins_bocpd_config(1e-3),
                        rising: true,
                        log_offset: None,
                    }
                    .build()
                    .unwrap(),
                );
                let mut m = Monitor::new(cfg, model.policy(), dets, Policy::alarm_only()).unwrap();
                for (t, inp, imu) in &rec {
                    let t0 = std::time::Instant::now();
                    if with_imu {
                        push_world_samples(&mut m, imu);
                    }
                    std::hint::black_box(m.tick(VehicleUs::from_us(*t), inp));
                    ns.push(t0.elapsed().as_nanos() as u64);
                }
            }
            ns.sort_unstable();
            let p = |q: f64| ns[((ns.len() - 1) as f64 * q) as usize];
            println!(
                "with_imu {with_imu}: {} ticks, p50 {} ns, p99 {} ns, max {} ns",
                ns.len(),
                p(0.5),
                p(0.99),
                ns[ns.len() - 1]
            );
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;
    use crate::monitor::NavSource;

    /// The paper's scenario, the shipped setup and its monitor (the tick's `ins`
    /// settings left at their defaults) responding with `policy`.
    fn setup(policy: &str) -> (Scenario, ShippedSetup, Monitor) {
        let shipped = ShippedSetup::load().unwrap();
        let scenario = Scenario::paper().unwrap();
        let model = &shipped.model;
        let mut cfg = TickConfig::from_scenario(&scenario, model.meta.state_scale, Mode::Fly);
        cfg.primary = shipped.primary;
        let dets = build_all(&shipped.specs).unwrap();
        let m = Monitor::new(cfg, model.policy(), dets, Policy::parse(policy).unwrap()).unwrap();
        (scenario, shipped, m)
    }

    /// Issue 14 (b): the paper's drift latches the alarm; the default chain's
    /// `extnav` step rolls the companion back, and for more than 10 simulated
    /// minutes of spoofed fixes after it the filter applies no GNSS update, every
    /// tick carries `Decision.extnav` and navigates on the companion (the σ bound
    /// escalates to LAND on the way: reported, the estimate still streamed); only
    /// `resume_gnss()` brings the fixes back.
    #[test]
    fn after_the_rollback_gnss_stays_out_for_ten_minutes_until_resumed() {
        let (scenario, _shipped, mut m) = setup(crate::config::DEFAULT_RESPONSE);
        let mut world = World::new(&scenario, Some(AttackKind::Drift), 900_000_011).unwrap();
        let conv = InputConverter::new(world.frame().home, scenario.obstacle.radius_m);
        let mut rollback_tick = None;
        let mut applied_at_rollback = 0;
        let mut escalated = false;
        let mut pending = Vec::new();
        let ten_min_ticks = (600.0 / scenario.dt_s) as usize;
        let mut t = 0usize;
        loop {
            let obs = world.observation();
            push_world_samples(&mut m, world.imu_samples());
            let spoofed = obs.attack_active;
            let tel = telemetry_from_observation(obs, world.frame());
            let inputs = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
            let d = m.tick(VehicleUs::from_us(tel.time_us), &inputs).clone();
            if let Some(r) = d.rollback {
                assert!(rollback_tick.is_none(), "the rollback is logged once");
                assert!(!r.limited);
                assert!(r.dropped_gnss > 0);
                let mut line = Vec::new();
                d.write_json(&mut line).unwrap();
                assert!(String::from_utf8_lossy(&line).contains("\"rollback\":{"));
                println!("tick {t}: {r:?}");
                rollback_tick = Some(t);
                applied_at_rollback = m.ins().gnss_applied();
                assert!(d.extnav.is_some());
            }
            if let Some(r0) = rollback_tick
                && t > r0
            {
                assert!(spoofed, "the fixes stay spoofed");
                assert_eq!(d.nav, NavSource::Companion, "tick {t}");
                assert!(d.extnav.is_some(), "tick {t}");
                assert_eq!(m.ins().gnss_applied(), applied_at_rollback, "tick {t}");
                assert!(m.ins().gnss_excluded());
                escalated |= d.actions.iter().any(|a| {
                    matches!(a, ResponseAction::StatusText { text, .. } if text.contains("escalating to mode:LAND"))
                });
                if t - r0 > ten_min_ticks {
                    break;
                }
            }
            assert!(
                t < 200 || rollback_tick.is_some(),
                "no rollback by tick {t}"
            );
            pending.clear();
            collect(&d.actions, &mut pending);
            while let Some(cmd) = pending.pop() {
                let next = m.on_command_outcome(&cmd, Outcome::Accepted);
                collect(next, &mut pending);
            }
            let v = d.setpoint_enu_m_s.map_or(Vector3::zeros(), Vector3::from);
            world.step(&WorldCommand::Velocity(v));
            t += 1;
        }
        println!(
            "{t} ticks flown, companion 1σ_h {:.1} m, {} GNSS updates applied before the rollback",
            m.ins().horizontal_sigma_m().unwrap_or(f64::NAN),
            applied_at_rollback
        );
        assert!(escalated, "the σ bound escalated to LAND");
        // Only the explicit command re-admits GNSS.
        m.resume_gnss();
        for _ in 0..5 {
            push_world_samples(&mut m, world.imu_samples());
            let tel = telemetry_from_observation(world.observation(), world.frame());
            let inputs = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
            m.tick(VehicleUs::from_us(tel.time_us), &inputs);
            world.step(&WorldCommand::Velocity(Vector3::zeros()));
        }
        assert!(!m.ins().gnss_excluded());
        assert!(m.ins().gnss_applied() >= applied_at_rollback + 4);
    }

    /// The calibration's hover: the vehicle holds its start for the whole hover,
    /// the statistic is there from the check's alignment to the end (all three
    /// shadow generations a 100 s hover reaches), finite and the same for the
    /// same seed; and `fly_ins_calibration` puts the hovers after the missions.
    #[test]
    fn a_calibration_hover_holds_and_has_the_statistic_to_its_end() {
        let shipped = ShippedSetup::load().unwrap();
        let scenario = Scenario::paper().unwrap();
        let ticks = scenario.max_steps as usize;
        let s = hover_ins_statistic(&scenario, &shipped.model, 900_300_001, ticks, shipped.ins)
            .unwrap();
        assert_eq!(s.len(), ticks);
        let first = s
            .iter()
            .position(|x| x.is_finite())
            .expect("never available");
        // Alignment (6 s) + the velocity part's minimum age (1 s) = tick 35 at
        // 5 Hz; a table without a velocity part starts at 12 s (tick 60).
        assert!((30..120).contains(&first), "available from tick {first}");
        assert!(s[first..].iter().all(|x| x.is_finite() && *x >= 0.0));
        let again = hover_ins_statistic(&scenario, &shipped.model, 900_300_001, ticks, shipped.ins)
            .unwrap();
        assert_eq!(
            s.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            again.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        let series = crate::eval::pipeline::fly_ins_calibration(
            &scenario,
            &shipped.model,
            "drift",
            2,
            1,
            1,
            shipped.ins,
        )
        .unwrap();
        assert_eq!(series.nominal.len(), 3, "2 missions + 1 hover");
        assert_eq!(series.nominal[2].len(), ticks, "the hover comes last");
        assert!(
            series.nominal[0].len() < ticks,
            "a mission ends at its goal"
        );
        assert_eq!(
            series.attacked.len(),
            4,
            "the drift, the 1 and 0.5 m/s drags, the altitude drift"
        );
    }

    /// Issue 14 (d): on nominal flights the default chain never engages (no
    /// rollback, no estimate streamed, GNSS navigation throughout) and the flight
    /// is the alarm-only flight, tick for tick.
    #[test]
    fn on_nominal_flights_the_fallback_never_engages() {
        for seed in [900_000_021u64, 900_000_022] {
            let (scenario, shipped, _) = setup("alarm");
            let fly = |policy: &str| {
                shipped
                    .fly(&scenario, Policy::parse(policy).unwrap(), None, seed)
                    .unwrap()
            };
            let a = fly(crate::config::DEFAULT_RESPONSE);
            let b = fly("alarm");
            assert_eq!(a.latch_step, None);
            assert!(a.rollback.is_none());
            assert_eq!(a.outcome, "goal");
            assert_eq!(a.truth_enu_m, b.truth_enu_m);
            assert_eq!(a.outcome, b.outcome);
            assert!(a.extnav_aiding_step.is_none());
        }
    }

    /// Issue 14: without the companion filter at the alarm (no IMU ever pushed)
    /// the default chain's `extnav` step is skipped to `ekf-source`, said in a
    /// STATUSTEXT; no rollback, no estimate streamed, navigation on the estimator.
    #[test]
    fn without_the_filter_extnav_is_skipped_to_ekf_source() {
        let (scenario, _shipped, mut m) = setup(crate::config::DEFAULT_RESPONSE);
        let mut world = World::new(&scenario, Some(AttackKind::Drift), 900_000_012).unwrap();
        let conv = InputConverter::new(world.frame().home, scenario.obstacle.radius_m);
        let mut said = false;
        for _ in 0..200 {
            let tel = telemetry_from_observation(world.observation(), world.frame());
            let inputs = conv.convert(&tel.gps, Some(&tel.global), Some(&tel.adsb), tel.receiver);
            let d = m.tick(VehicleUs::from_us(tel.time_us), &inputs).clone();
            said |= d.actions.iter().any(|a| {
                matches!(a, ResponseAction::StatusText { text, .. } if text == "driftguard: extnav skipped (no IMU yet)")
            });
            assert!(d.extnav.is_none() && d.rollback.is_none());
            if d.first_alarm {
                assert!(d.actions.contains(&ResponseAction::NavigateOnEstimator));
                assert!(!d.actions.contains(&ResponseAction::NavigateOnCompanion));
            }
            let v = d.setpoint_enu_m_s.map_or(Vector3::zeros(), Vector3::from);
            world.step(&WorldCommand::Velocity(v));
        }
        assert!(m.latched() && said);
        assert_eq!(m.nav_source(), NavSource::Estimator);
        assert!(m.rollback().is_none());
    }
}
