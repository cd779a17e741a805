//! The world: one episode of the UAV, the obstacle, the GNSS sky, the
//! spoofer and the estimator, advanced one agent tick at a time.
//!
//! [`World::step`] is pure (no clocks, no I/O): it takes the command for this
//! tick, flies it under the kinematic limits (eq 8), then reports what every
//! sensor says at the new time ([`Observation`]): the perceived GNSS fix with
//! the receiver's diagnostics (pseudoranges per eq 1, optionally rewritten by
//! the spoofer per eq 13–14, solved per eq 2–7), the inertial estimate, the
//! estimator's output and the obstacle's ADS-B track, with the ground truth
//! alongside. [`World::outcome`] judges the episode on the truth.
//!
//! Determinism: scenario + attack + seed fix every byte. Each consumer draws
//! from its own stream `rng::derived(seed, k)` ([`streams`]) so adding draws
//! to one never shifts another. Times are `step·dt` (never accumulated).
//! No allocation per step: the satellite and measurement buffers are reused.
//!
//! Order within a tick: fly (vehicle), advance the clock and the inertial
//! mechanisation, sample the IMU, attitude and barometer of the tick
//! ([`World::imu_samples`], from the inertial draws and their own streams),
//! then sense at t = (step + 1)·dt: satellites, pseudoranges,
//! spoofer, receiver solve (the last good fix is held when a solve fails), the
//! GNSS correction of the inertial state (only with source = GNSS and a good
//! fix), the ADS-B track, and finally the outcome. Collision is judged on the
//! closest approach within the tick (both bodies move linearly over a tick).
//! The first outcome is latched: [`World::outcome`] keeps reporting it, while
//! `step` keeps simulating (a SITL autopilot may hover on after the goal);
//! an episode loop simply stops at the first `Some`.

use crate::flow::{self, FlowInputs, FlowParams};
use crate::geo::LocalFrame;
use crate::gnss::{
    AttackKind, Constellation, Fix, GnssError, Measurement, Receiver, ReceiverClock, SatState,
    SolveError, SpoofContext, Spoofer, pseudoranges, range_rates, solve_velocity,
};
use crate::inertial::Inertial;
use crate::obstacle::{AdsbTrack, Obstacle};
use crate::rng::{self, Rng, uniform_in};
use crate::scenario::Scenario;
use crate::sensors::{ImuSample, Sensors, TickInput};
use crate::vehicle::Vehicle;
use nalgebra::Vector3;

/// The RNG stream numbers given to [`rng::derived`].
pub mod streams {
    /// Start-position jitter.
    pub const START: u64 = 1;
    /// Obstacle timing and offset jitter.
    pub const OBSTACLE: u64 = 2;
    /// Constellation layout (if the preset draws any).
    pub const CONSTELLATION: u64 = 3;
    /// Receiver clock random walk.
    pub const CLOCK: u64 = 4;
    /// Pseudorange code noise.
    pub const GNSS_NOISE: u64 = 5;
    /// The spoofer's own draws.
    pub const SPOOFER: u64 = 6;
    /// Inertial bias and noise (also the accelerometer's error: the IMU
    /// samples reuse these draws, [`crate::sensors`]).
    pub const INERTIAL: u64 = 7;
    /// The published attitude's per-episode error (new with the sensors).
    pub const ATTITUDE_ERROR: u64 = 8;
    /// Barometer drift rate and noise (new with the sensors).
    pub const BARO: u64 = 9;
    /// Range-rate (Doppler) noise, the genuine and the spoofed (new with the
    /// receiver's velocity; a stream of its own so that no earlier draw moves).
    pub const DOPPLER: u64 = 10;
}

/// Errors building a world.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum WorldError {
    #[error(transparent)]
    Gnss(#[from] GnssError),
}

/// The estimator's position source (ArduPilot's EKF source sets 1 and 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// GNSS-aided (source set 1).
    Gnss,
    /// Inertial dead reckoning only (source set 2): the fallback.
    Inertial,
}

impl Source {
    /// Lower-case name (`gnss`, `inertial`).
    pub fn name(self) -> &'static str {
        match self {
            Source::Gnss => "gnss",
            Source::Inertial => "inertial",
        }
    }
}

/// What the vehicle is told to do for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Velocity setpoint, ENU m/s (tracked within the limits).
    Velocity(Vector3<f64>),
    /// Fly the flow field with these parameters, evaluated at the navigation
    /// position ([`Observation::nav_pos_enu_m`]) and the ADS-B track.
    Flow(FlowParams),
    /// Fly the flow field with the parameters an action a ∈ [−1, 1]³ decodes
    /// to ([`FlowParams::from_action`]).
    Action([f64; 3]),
}

/// How an episode ended (judged on the truth).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Within the success radius of the goal.
    Goal,
    /// Touched the obstacle sphere.
    Collision,
    /// Outside the arena box.
    LeftArena,
    /// `max_steps` reached.
    Timeout,
}

impl Outcome {
    /// Lower-case name (`goal`, `collision`, `left-arena`, `timeout`).
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Goal => "goal",
            Outcome::Collision => "collision",
            Outcome::LeftArena => "left-arena",
            Outcome::Timeout => "timeout",
        }
    }
}

/// Position and velocity, ENU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// ENU metres.
    pub pos_enu_m: Vector3<f64>,
    /// ENU m/s.
    pub vel_enu_m_s: Vector3<f64>,
}

/// What the GNSS receiver reports this tick.
#[derive(Debug, Clone, PartialEq)]
pub struct GnssReport {
    /// Perceived position, ENU metres (the last good fix when this tick's
    /// solve failed; the true start before any good fix).
    pub pos_enu_m: Vector3<f64>,
    /// The same position, ECEF metres.
    pub pos_ecef_m: Vector3<f64>,
    /// This tick's solve: the fix with its diagnostics (clock, sats,
    /// iterations, DOPs, χ²), or why there is none.
    pub solve: Result<Fix, SolveError>,
    /// The step of the fix `pos_enu_m` comes from (None: no good fix yet).
    pub last_good_step: Option<u32>,
    /// Satellites above the mask this tick.
    pub sats_visible: usize,
    /// This tick's velocity solution from the range rates (None without a
    /// fix this tick, or with `gnss.doppler_sigma_m_s` = 0).
    pub velocity: Option<GnssVelocity>,
}

/// The receiver's velocity solution, local ENU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnssVelocity {
    /// ENU m/s (the spoofed motion's while spoofed: the spoofer's Doppler is
    /// consistent with the position it fakes).
    pub vel_enu_m_s: Vector3<f64>,
    /// 1σ per horizontal component, m/s.
    pub sigma_h_m_s: f64,
}

/// The inertial dead-reckoning estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InertialEstimate {
    /// ENU metres.
    pub pos_enu_m: Vector3<f64>,
    /// ENU m/s.
    pub vel_enu_m_s: Vector3<f64>,
    /// Seconds since the last GNSS correction (0 while GNSS-aided).
    pub since_correction_s: f64,
}

/// The estimator's output (what GLOBAL_POSITION_INT carries).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorOutput {
    /// ENU metres.
    pub pos_enu_m: Vector3<f64>,
    /// ENU m/s.
    pub vel_enu_m_s: Vector3<f64>,
    pub source: Source,
    /// What the estimate rests on this tick (GNSS, the companion's external
    /// navigation, or dead reckoning alone).
    pub aiding: Aiding,
}

/// What the estimator's output rests on this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Aiding {
    /// Source set 1: GNSS-aided.
    Gnss,
    /// Source set 2 with a fresh external navigation estimate (the companion's
    /// ODOMETRY, at most [`EXTNAV_FRESH_S`] old): the estimator navigates on it.
    ExternalNav,
    /// Source set 2 without a fresh external estimate: dead reckoning from the
    /// last estimate.
    DeadReckoning,
}

impl Aiding {
    /// Lower-case name (`gnss`, `extnav`, `dead_reckoning`).
    pub fn name(self) -> &'static str {
        match self {
            Aiding::Gnss => "gnss",
            Aiding::ExternalNav => "extnav",
            Aiding::DeadReckoning => "dead_reckoning",
        }
    }
}

/// An external navigation estimate (what a companion streams as ODOMETRY to an
/// autopilot whose EKF source set 2 is ExternalNav: ArduPilot EK3_SRC2_POSXY = 6).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExternalNav {
    /// Simulation time the estimate is valid at, s.
    pub t_s: f64,
    /// Position, ENU metres about home.
    pub pos_enu_m: Vector3<f64>,
    /// Velocity, ENU m/s.
    pub vel_enu_m_s: Vector3<f64>,
}

/// How old an external navigation estimate may be and still be navigated on, s
/// (the design's "fresh, say ≤ 0.5 s"; ArduPilot's EKF3 treats external nav as
/// timed out after a comparable few hundred ms without data).
pub const EXTNAV_FRESH_S: f64 = 0.5;

/// Everything the sensors report at one tick, with the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub step: u32,
    pub t_s: f64,
    /// Ground truth (for scoring only; the agent must not see it).
    pub truth: Kinematics,
    pub gnss: GnssReport,
    pub inertial: InertialEstimate,
    pub estimator: EstimatorOutput,
    /// The obstacle's ADS-B track (not spoofed).
    pub obstacle: AdsbTrack,
    /// Is the spoofer transmitting this tick?
    pub attack_active: bool,
}

impl Observation {
    /// The position navigation uses: the perceived GNSS fix while the source
    /// is GNSS, the inertial estimate after the switch to inertial.
    pub fn nav_pos_enu_m(&self) -> Vector3<f64> {
        match self.estimator.source {
            Source::Gnss => self.gnss.pos_enu_m,
            Source::Inertial => self.estimator.pos_enu_m,
        }
    }

    /// The paper's state Φ_t (eq 9), unscaled, from the navigation position
    /// and the ADS-B track: [P_rel·(|P_rel| − R)/|P_rel| (the vector to the
    /// obstacle's surface), P_goal − P_UAV, v_obs], P_rel = P_obs − P_UAV.
    pub fn eq9_state(&self, goal_enu_m: &Vector3<f64>) -> [f64; 9] {
        let p = self.nav_pos_enu_m();
        let rel = self.obstacle.pos_enu_m - p;
        let d = rel.norm();
        let surf = if d > 1e-12 {
            rel * ((d - self.obstacle.radius_m) / d)
        } else {
            Vector3::zeros()
        };
        let g = goal_enu_m - p;
        let v = self.obstacle.vel_enu_m_s;
        [surf.x, surf.y, surf.z, g.x, g.y, g.z, v.x, v.y, v.z]
    }
}

/// One episode.
#[derive(Debug, Clone)]
pub struct World {
    scenario: Scenario,
    frame: LocalFrame,
    attack: Option<AttackKind>,
    start_enu_m: Vector3<f64>,
    vehicle: Vehicle,
    obstacle: Obstacle,
    constellation: Constellation,
    clock: ReceiverClock,
    receiver: Receiver,
    spoofer: Option<Spoofer>,
    ins: Inertial,
    sensors: Sensors,
    /// This tick's IMU / attitude / baro samples (reused buffer).
    imu: Vec<ImuSample>,
    source: Source,
    /// The last external navigation estimate received (source set 2 uses it while fresh).
    extnav: Option<ExternalNav>,
    rng_clock: Rng,
    rng_noise: Rng,
    rng_spoof: Rng,
    rng_doppler: Rng,
    rng_ins: Rng,
    sats: Vec<SatState>,
    meas: Vec<Measurement>,
    /// This tick's range rates, one per `meas` (reused buffer).
    rates: Vec<f64>,
    obs: Observation,
    outcome: Option<Outcome>,
    min_separation_m: f64,
}

impl World {
    /// A new episode of `scenario` under `attack` (None: nominal) for `seed`,
    /// observed at step 0.
    ///
    /// # Errors
    /// The GNSS configuration cannot give a sky.
    pub fn new(
        scenario: &Scenario,
        attack: Option<AttackKind>,
        seed: u64,
    ) -> Result<World, WorldError> {
        let frame = scenario.frame();
        let mut rng_start = rng::derived(seed, streams::START);
        let j = scenario.start_jitter_m;
        let start_enu_m = scenario.start_enu_m
            + Vector3::new(
                uniform_in(&mut rng_start, -j.x, j.x),
                uniform_in(&mut rng_start, -j.y, j.y),
                uniform_in(&mut rng_start, -j.z, j.z),
            );
        let goal = scenario.goal_enu_m;
        let vehicle = Vehicle::at_rest(start_enu_m, goal);
        let mut rng_obs = rng::derived(seed, streams::OBSTACLE);
        let obstacle = Obstacle::new(
            &scenario.obstacle,
            &start_enu_m,
            &goal,
            scenario.cruise_speed_m_s,
            &mut rng_obs,
        );
        let mut rng_const = rng::derived(seed, streams::CONSTELLATION);
        let constellation =
            Constellation::new(&scenario.gnss.constellation, &frame, &mut rng_const)?;
        let mut rng_clock = rng::derived(seed, streams::CLOCK);
        let clock = ReceiverClock::new(&scenario.gnss.clock, &mut rng_clock);
        let start_ecef = frame.enu_to_ecef(&start_enu_m);
        // Warm-started at the start position (the receiver's last known fix).
        let receiver = Receiver::with_guess(scenario.gnss.code_sigma_m, start_ecef);
        let spoofer = attack.map(|k| Spoofer::new(k, &scenario.attack, &frame));
        let mut rng_ins = rng::derived(seed, streams::INERTIAL);
        let ins = Inertial::new(
            &scenario.inertial,
            start_enu_m,
            Vector3::zeros(),
            &mut rng_ins,
        );
        let mut rng_att = rng::derived(seed, streams::ATTITUDE_ERROR);
        let mut sensors = Sensors::new(
            &scenario.sensors,
            scenario.dt_s,
            scenario.home.alt_m,
            &mut rng_att,
            rng::derived(seed, streams::BARO),
        );
        let mut imu = Vec::with_capacity(sensors.samples_per_tick() as usize);
        sensors.align(
            &ins.accel_bias_m_s2,
            vehicle.course_rad,
            start_enu_m.z,
            &mut imu,
        );
        let obs = Observation {
            step: 0,
            t_s: 0.0,
            truth: Kinematics {
                pos_enu_m: start_enu_m,
                vel_enu_m_s: Vector3::zeros(),
            },
            gnss: GnssReport {
                pos_enu_m: start_enu_m,
                pos_ecef_m: start_ecef,
                solve: Err(SolveError::TooFewSatellites { have: 0 }),
                last_good_step: None,
                sats_visible: 0,
                velocity: None,
            },
            inertial: InertialEstimate {
                pos_enu_m: start_enu_m,
                vel_enu_m_s: Vector3::zeros(),
                since_correction_s: 0.0,
            },
            estimator: EstimatorOutput {
                pos_enu_m: start_enu_m,
                vel_enu_m_s: Vector3::zeros(),
                source: Source::Gnss,
                aiding: Aiding::Gnss,
            },
            obstacle: obstacle.track_at(0.0),
            attack_active: false,
        };
        let min_separation_m = (start_enu_m - obstacle.pos_at(0.0)).norm() - obstacle.radius_m;
        let mut world = World {
            scenario: scenario.clone(),
            frame,
            attack,
            start_enu_m,
            vehicle,
            obstacle,
            constellation,
            clock,
            receiver,
            spoofer,
            ins,
            sensors,
            imu,
            source: Source::Gnss,
            extnav: None,
            rng_clock,
            rng_noise: rng::derived(seed, streams::GNSS_NOISE),
            rng_spoof: rng::derived(seed, streams::SPOOFER),
            rng_doppler: rng::derived(seed, streams::DOPPLER),
            rng_ins,
            sats: Vec::with_capacity(64),
            meas: Vec::with_capacity(64),
            rates: Vec::with_capacity(64),
            obs,
            outcome: None,
            min_separation_m,
        };
        world.sense();
        Ok(world)
    }

    /// What the sensors report now.
    pub fn observation(&self) -> &Observation {
        &self.obs
    }

    /// Advance one dt under `cmd` and report the new observation. The
    /// simulation goes on after an outcome; the outcome stays the first one.
    pub fn step(&mut self, cmd: &Command) -> &Observation {
        let dt = self.scenario.dt_s;
        let v_cmd = match cmd {
            Command::Velocity(v) => *v,
            Command::Flow(p) => self.flow_command(p),
            Command::Action(a) => self.flow_command(&FlowParams::from_action(*a)),
        };
        let p0 = self.vehicle.pos_enu_m;
        let v0 = self.vehicle.vel_enu_m_s;
        let t0 = self.obs.t_s;
        let course0 = self.vehicle.course_rad;
        self.vehicle.step(&v_cmd, &self.scenario.limits, dt);
        let accel = (self.vehicle.vel_enu_m_s - v0) / dt;

        self.obs.step += 1;
        self.obs.t_s = f64::from(self.obs.step) * dt;
        self.clock.step(dt, &mut self.rng_clock);
        self.ins.propagate(&accel, dt, &mut self.rng_ins);
        let input = TickInput {
            step: self.obs.step,
            dt_s: dt,
            accel_enu_m_s2: accel,
            accel_bias_enu_m_s2: self.ins.accel_bias_m_s2,
            accel_noise_enu_m_s2: self.ins.last_noise_m_s2,
            course_prev_rad: course0,
            course_rad: self.vehicle.course_rad,
            up_prev_m: p0.z,
            vel_enu_m_s: self.vehicle.vel_enu_m_s,
        };
        self.sensors.tick(&input, &mut self.imu);
        self.sense();
        self.judge(&p0, t0);
        &self.obs
    }

    /// The flow-field velocity for `params` at the navigation position and
    /// the current ADS-B track (what [`Command::Flow`] flies), ENU m/s.
    pub fn flow_command(&self, params: &FlowParams) -> Vector3<f64> {
        flow::velocity(&self.flow_inputs(&self.obs.nav_pos_enu_m()), params)
    }

    /// The flow field's inputs at `pos_enu_m` with this scene's goal, cruise,
    /// speed limit and the current ADS-B track.
    pub fn flow_inputs(&self, pos_enu_m: &Vector3<f64>) -> FlowInputs {
        FlowInputs {
            pos_enu_m: *pos_enu_m,
            goal_enu_m: self.scenario.goal_enu_m,
            obstacle_pos_enu_m: self.obs.obstacle.pos_enu_m,
            obstacle_vel_enu_m_s: self.obs.obstacle.vel_enu_m_s,
            obstacle_radius_m: self.obs.obstacle.radius_m,
            cruise_speed_m_s: self.scenario.cruise_speed_m_s,
            speed_limit_m_s: self.scenario.limits.speed_m_s,
        }
    }

    /// This tick's IMU, attitude and barometer samples, oldest first: n =
    /// imu_rate_hz·dt of them at t_{k−1} + i·dt/n (i = 1..n, the last at
    /// this tick's time); before the first tick, one aligned sample at t = 0.
    /// Fields and units: [`ImuSample`]; the error model: [`crate::sensors`].
    /// The spoofer never touches them.
    pub fn imu_samples(&self) -> &[ImuSample] {
        &self.imu
    }

    /// The sensors' per-episode state (attitude error, baro drift rate).
    pub fn sensors(&self) -> &Sensors {
        &self.sensors
    }

    /// How the episode ended, if it has (the first outcome, latched).
    pub fn outcome(&self) -> Option<Outcome> {
        self.outcome
    }

    /// Switch the estimator's source. Switching to inertial starts dead
    /// reckoning from the current (last good) estimate; switching back to
    /// GNSS resumes the corrections at the next good fix.
    pub fn set_source(&mut self, source: Source) {
        self.source = source;
        self.obs.estimator.source = source;
    }

    /// An external navigation estimate (the companion's ODOMETRY). In source
    /// set 2 ([`Source::Inertial`]) the estimator navigates on the latest one
    /// while it is at most [`EXTNAV_FRESH_S`] old at a tick (its position carried
    /// forward by its velocity over the age), and dead-reckons from the last
    /// estimate otherwise. In source set 1 it is kept but not used. An estimate
    /// from the future (t_s beyond the tick) or with a non-finite field is ignored.
    pub fn set_external_nav(&mut self, est: ExternalNav) {
        let finite = est.t_s.is_finite()
            && est.pos_enu_m.iter().all(|x| x.is_finite())
            && est.vel_enu_m_s.iter().all(|x| x.is_finite());
        if finite {
            self.extnav = Some(est);
        }
    }

    /// The estimator's current source.
    pub fn source(&self) -> Source {
        self.source
    }

    /// The goal, ENU metres.
    pub fn goal_enu_m(&self) -> Vector3<f64> {
        self.scenario.goal_enu_m
    }

    /// This episode's (jittered) start, ENU metres.
    pub fn start_enu_m(&self) -> Vector3<f64> {
        self.start_enu_m
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The tick, seconds.
    pub fn dt_s(&self) -> f64 {
        self.scenario.dt_s
    }

    /// The local ENU frame about home.
    pub fn frame(&self) -> &LocalFrame {
        &self.frame
    }

    /// The attack this episode runs (None: nominal).
    pub fn attack(&self) -> Option<AttackKind> {
        self.attack
    }

    /// The obstacle's true motion (for scoring and plots).
    pub fn obstacle(&self) -> &Obstacle {
        &self.obstacle
    }

    /// Smallest true distance from the vehicle to the obstacle's surface so
    /// far, metres (negative: inside).
    pub fn min_separation_m(&self) -> f64 {
        self.min_separation_m
    }

    /// Sense at the current step: GNSS, inertial correction, ADS-B.
    fn sense(&mut self) {
        let step = self.obs.step;
        let t_s = self.obs.t_s;
        let truth = self.vehicle.pos_enu_m;
        let truth_ecef = self.frame.enu_to_ecef(&truth);
        let bias = self.clock.bias_m();
        let sigma = self.scenario.gnss.code_sigma_m;
        self.constellation.visible(t_s, &truth_ecef, &mut self.sats);
        pseudoranges(
            &truth_ecef,
            bias,
            &self.sats,
            sigma,
            &mut self.rng_noise,
            &mut self.meas,
        );
        let doppler_sigma = self.scenario.gnss.doppler_sigma_m_s;
        let truth_vel = self.vehicle.vel_enu_m_s;
        if doppler_sigma > 0.0 {
            // The spoofer's rates replace these; they are not computed, only drawn.
            let overwritten = self
                .spoofer
                .as_ref()
                .map_or(0, |sp| sp.rewritten(step, self.sats.len()));
            range_rates(
                &truth_ecef,
                &self.frame.rotate_to_ecef(&truth_vel),
                0.0,
                &self.sats,
                doppler_sigma,
                overwritten,
                &mut self.rng_doppler,
                &mut self.rates,
            );
        }
        let mut attack_active = false;
        if let Some(sp) = self.spoofer.as_mut() {
            attack_active = sp.active(step);
            let ctx = SpoofContext {
                step,
                t_s,
                truth_enu_m: truth,
                clock_bias_m: bias,
                sigma_m: sigma,
            };
            sp.apply(&ctx, &mut self.meas, &mut self.rng_spoof);
            if doppler_sigma > 0.0 {
                sp.apply_rates(
                    &ctx,
                    &truth_vel,
                    self.scenario.dt_s,
                    0.0,
                    doppler_sigma,
                    &self.meas,
                    &mut self.rates,
                    &mut self.rng_doppler,
                );
            }
        }
        let solve = self.receiver.solve(&self.meas);
        let velocity = match &solve {
            Ok(fix) if doppler_sigma > 0.0 => {
                solve_velocity(fix, &self.meas, &self.rates, doppler_sigma)
                    .ok()
                    .map(|v| GnssVelocity {
                        vel_enu_m_s: self.frame.rotate_to_enu(&v.vel_ecef_m_s),
                        sigma_h_m_s: v.sigma_h_m_s,
                    })
                    .filter(|v| v.vel_enu_m_s.iter().all(|x| x.is_finite()))
            }
            _ => None,
        };
        let g = &mut self.obs.gnss;
        g.velocity = velocity;
        if let Ok(fix) = &solve {
            let enu = self.frame.ecef_to_enu(&fix.pos_ecef_m);
            if enu.iter().all(|x| x.is_finite()) {
                g.pos_ecef_m = fix.pos_ecef_m;
                g.pos_enu_m = enu;
                g.last_good_step = Some(step);
                if self.source == Source::Gnss {
                    self.ins.correct(&enu, self.scenario.dt_s);
                }
            }
        }
        g.solve = solve;
        g.sats_visible = self.sats.len();

        self.obs.truth = Kinematics {
            pos_enu_m: truth,
            vel_enu_m_s: self.vehicle.vel_enu_m_s,
        };
        let mut aiding = match self.source {
            Source::Gnss => Aiding::Gnss,
            Source::Inertial => Aiding::DeadReckoning,
        };
        if self.source == Source::Inertial
            && let Some(e) = self.extnav
        {
            let age_s = t_s - e.t_s;
            if (-1e-9..=EXTNAV_FRESH_S).contains(&age_s) {
                self.ins.pos_enu_m = e.pos_enu_m + e.vel_enu_m_s * age_s.max(0.0);
                self.ins.vel_enu_m_s = e.vel_enu_m_s;
                aiding = Aiding::ExternalNav;
            }
        }
        self.obs.inertial = InertialEstimate {
            pos_enu_m: self.ins.pos_enu_m,
            vel_enu_m_s: self.ins.vel_enu_m_s,
            since_correction_s: self.ins.since_correction_s,
        };
        self.obs.estimator = EstimatorOutput {
            pos_enu_m: self.ins.pos_enu_m,
            vel_enu_m_s: self.ins.vel_enu_m_s,
            source: self.source,
            aiding,
        };
        self.obs.obstacle = self.obstacle.track_at(t_s);
        self.obs.attack_active = attack_active;
    }

    /// Judge the tick that moved the vehicle from `p0` at `t0` to now.
    fn judge(&mut self, p0: &Vector3<f64>, t0: f64) {
        let p1 = self.vehicle.pos_enu_m;
        let t1 = self.obs.t_s;
        // Relative position obstacle→vehicle is linear over the tick.
        let r0 = p0 - self.obstacle.pos_at(t0);
        let r1 = p1 - self.obstacle.pos_at(t1);
        let dr = r1 - r0;
        let dr2 = dr.norm_squared();
        let s = if dr2 > 0.0 {
            (-r0.dot(&dr) / dr2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let closest_m = (r0 + dr * s).norm();
        let sep = closest_m - self.obstacle.radius_m;
        if sep < self.min_separation_m {
            self.min_separation_m = sep;
        }
        if self.outcome.is_some() {
            return;
        }
        self.outcome = if sep <= 0.0 {
            Some(Outcome::Collision)
        } else if (p1 - self.scenario.goal_enu_m).norm() <= self.scenario.success_radius_m {
            Some(Outcome::Goal)
        } else if !self.scenario.arena.contains(&p1) {
            Some(Outcome::LeftArena)
        } else if self.obs.step >= self.scenario.max_steps {
            Some(Outcome::Timeout)
        } else {
            None
        };
    }
}
