//! The pure tick: one GNSS fix in, one decision out (STYLE habit 1).
//!
//! [`Monitor::tick`]`(now_us, &TickInputs) -> &Decision` is synchronous, does
//! no I/O and reads no clock: time is the argument. The daemon (tokio),
//! `replay` (a tlog) and `eval` (the in-process world) all call it, and all
//! build its inputs with the ONE conversion [`InputConverter::convert`] from
//! the link's typed telemetry ([`crate::link::telemetry`]); the in-process
//! world first becomes the same telemetry values with
//! [`telemetry_from_observation`] (quantised as MAVLink carries them), so
//! the in-process and the UDP paths share every step after the wire.
//!
//! One tick:
//! 1. the navigation position: the GNSS fix, or — once the response has
//!    started an `ekf-source` step — the estimator's position;
//! 2. Φ_t (paper eq 9) with [`build_state`] from that position, the ADS-B
//!    obstacle (or the virtual obstacle, below) and the goal;
//! 3. a_t = μ(Φ_t) (actor), the flow-field velocity for a_t (DESIGN §3,
//!    eq 8's input) — the setpoint in `fly` mode, only proposed in `watch`;
//! 4. q_t = Q(Φ_t, a_t) (critic);
//! 5. every configured detector on its signal (q_t, its increment
//!    Δq_t = q_t − q_{t−1}, or the position innovation
//!    |P̂_t − (P̂_{t−1} + dt·ū_{t−1})|), with the receiver's χ²
//!    when the inputs carry it;
//! 6. the latch: the primary detector's first alarm latches the monitor's
//!    alarm for the rest of the flight (a detection triggers a fallback; it
//!    is never un-triggered), and starts the response policy
//!    ([`super::response`]); each detector is also latched on its own first
//!    alarm for the evaluation's metrics.
//!
//! Degraded ticks: no 3-D fix, a non-finite fix / estimator / Φ / q, time
//! going backwards, or navigation on the estimator with no estimator yet —
//! the tick is skipped and flagged ([`TickStatus`]), no detector sees it,
//! no setpoint is emitted; NaN never reaches a detector.
//!
//! Receiver diagnostics (χ², satellites used) exist in-process and when the
//! SITL publishes them; GPS_RAW_INT from a real autopilot has neither, so
//! the signal-threshold detector then runs its innovation gate only (its χ²
//! test needs N > 4 satellites with a χ²; we pass N = 0).
//!
//! No obstacle (real logs carry no ADS-B): a VIRTUAL obstacle, stationary,
//! of the protection radius, parked [`TickConfig::virtual_obstacle_range_m`]
//! (default 100 m) straight behind the vehicle (away from the goal). This
//! keeps Φ's surface block in the range the agent saw in training after the
//! real obstacle had passed (a far-away parked sphere would push it far
//! out of range), and the flow field's modulation is ≈ identity.
//!
//! Decision log: [`Decision::write_json`] prints one JSON line with a fixed
//! field order; floats are printed by `serde_json` (ryu: the shortest string
//! that round-trips), so the same inputs give the same bytes.

use driftguard_sitl::flow::{self, FlowInputs};
use driftguard_sitl::geo::{Geodetic, LocalFrame};
use driftguard_sitl::scenario::Scenario;
use driftguard_sitl::world::Observation;
use nalgebra::Vector3;
use serde::ser::{SerializeMap, SerializeSeq};

use super::response::{Policy, Response, ResponseAction, ResponseState};
use crate::agent::{
    ACTION_DIM, Policy as AgentPolicy, STATE_DIM, StateScale, build_state, flow_params,
};
use crate::detect::threshold::SignalThreshold;
use crate::detect::{Detector, Diagnostics, GnssDiagnostics, Sample, SkipReason, Verdict};
use crate::link::command::Outcome;
use crate::link::encode::Command;
use crate::link::telemetry::{AdsbVehicle, FixType, GlobalPosition, GpsRaw, HomePosition};

/// Who flies the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// The agent flies: the flow-field velocity is the setpoint.
    Fly,
    /// The autopilot flies; the actor's velocity is only proposed and scored.
    Watch,
}

impl Mode {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Fly => "fly",
            Mode::Watch => "watch",
        }
    }
}

/// The position the tick navigates on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NavSource {
    /// The GNSS fix (GPS_RAW_INT).
    Gnss,
    /// The estimator's output (GLOBAL_POSITION_INT), after an `ekf-source` fallback.
    Estimator,
}

impl NavSource {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            NavSource::Gnss => "gnss",
            NavSource::Estimator => "estimator",
        }
    }
}

/// The receiver's own integrity numbers for the fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReceiverDiagnostics {
    /// χ² = Σ δ_i²/σ² of the post-fit residuals (sats − 4 degrees of freedom).
    pub chi2: f64,
    /// Satellites used in the fix, N.
    pub sats: usize,
}

/// The GNSS fix of this tick, local ENU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixInput {
    /// Perceived position P̂_t, ENU metres about home.
    pub pos_enu_m: Vector3<f64>,
    /// χ² and satellites, when the source publishes them.
    pub receiver: Option<ReceiverDiagnostics>,
}

/// The obstacle track, local ENU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleInput {
    /// Centre, ENU metres.
    pub pos_enu_m: Vector3<f64>,
    /// Velocity, ENU m/s.
    pub vel_enu_m_s: Vector3<f64>,
    /// Protection radius R, metres (configured: ADS-B carries none).
    pub radius_m: f64,
}

/// The estimator's output, local ENU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorInput {
    /// Position, ENU metres.
    pub pos_enu_m: Vector3<f64>,
    /// Velocity, ENU m/s.
    pub vel_enu_m_s: Vector3<f64>,
}

/// Everything one tick consumes (mavlink-free, SI units, local ENU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickInputs {
    /// The fix; `None` when GPS_RAW_INT has no 3-D fix (the tick is skipped).
    pub fix: Option<FixInput>,
    /// The latest obstacle track; `None` → the virtual obstacle.
    pub obstacle: Option<ObstacleInput>,
    /// The latest estimator output; needed after an `ekf-source` fallback.
    pub estimator: Option<EstimatorInput>,
}

/// Telemetry → [`TickInputs`]: the one conversion, used by the daemon,
/// replay and the evaluation.
///
/// Altitudes: every altitude is taken above mean sea level (GPS_RAW_INT.alt,
/// GLOBAL_POSITION_INT.alt, HOME_POSITION.altitude, ADSB_VEHICLE.altitude)
/// and the local frame's up axis is height above home's MSL altitude
/// (geoid separation is the same at home and over the flight, well below a
/// metre across the arena).
#[derive(Debug, Clone)]
pub struct InputConverter {
    frame: LocalFrame,
    protection_radius_m: f64,
}

impl InputConverter {
    /// A converter about `home` (geodetic; `alt_m` is the MSL altitude of home).
    pub fn new(home: Geodetic, protection_radius_m: f64) -> Self {
        Self {
            frame: LocalFrame::new(home),
            protection_radius_m,
        }
    }

    /// A converter about HOME_POSITION.
    pub fn from_home(home: &HomePosition, protection_radius_m: f64) -> Self {
        Self::new(
            Geodetic::from_deg(home.lat_deg, home.lon_deg, home.alt_msl_m),
            protection_radius_m,
        )
    }

    /// The local frame.
    pub fn frame(&self) -> &LocalFrame {
        &self.frame
    }

    /// The protection radius given to ADS-B tracks, metres.
    pub fn protection_radius_m(&self) -> f64 {
        self.protection_radius_m
    }

    fn enu(&self, lat_deg: f64, lon_deg: f64, alt_m: f64) -> Vector3<f64> {
        self.frame
            .geodetic_to_enu(&Geodetic::from_deg(lat_deg, lon_deg, alt_m))
    }

    /// The tick's inputs from the latest telemetry: this GPS_RAW_INT, the
    /// latest GLOBAL_POSITION_INT and ADSB_VEHICLE if any, and receiver
    /// diagnostics if the source has them. An ADS-B report without valid
    /// coordinates counts as no obstacle; without a valid altitude the
    /// obstacle is put at the fix's height; without a valid velocity it is
    /// taken as stationary.
    pub fn convert(
        &self,
        gps: &GpsRaw,
        estimator: Option<&GlobalPosition>,
        adsb: Option<&AdsbVehicle>,
        receiver: Option<ReceiverDiagnostics>,
    ) -> TickInputs {
        let fix = gps.fix_type.is_3d().then(|| FixInput {
            pos_enu_m: self.enu(gps.lat_deg, gps.lon_deg, gps.alt_msl_m),
            receiver,
        });
        let estimator = estimator.map(|g| EstimatorInput {
            pos_enu_m: self.enu(g.lat_deg, g.lon_deg, g.alt_msl_m),
            vel_enu_m_s: Vector3::new(g.ve_m_s, g.vn_m_s, -g.vd_m_s),
        });
        let obstacle = adsb.filter(|a| a.coords_valid()).map(|a| {
            let mut pos = self.enu(a.lat_deg, a.lon_deg, a.altitude_m);
            if !a.altitude_valid() {
                pos.z = fix.map_or(0.0, |f| f.pos_enu_m.z);
            }
            let vel = if a.velocity_valid() && a.heading_valid() {
                let (s, c) = a.heading_deg.to_radians().sin_cos();
                Vector3::new(
                    a.hor_velocity_m_s * s,
                    a.hor_velocity_m_s * c,
                    a.ver_velocity_m_s,
                )
            } else {
                Vector3::zeros()
            };
            ObstacleInput {
                pos_enu_m: pos,
                vel_enu_m_s: vel,
                radius_m: self.protection_radius_m,
            }
        });
        TickInputs {
            fix,
            obstacle,
            estimator,
        }
    }
}

/// The telemetry an in-process world observation stands for (what the
/// SITL would put on the wire), to go through [`InputConverter::convert`].
#[derive(Debug, Clone, PartialEq)]
pub struct ObservedTelemetry {
    /// GPS_RAW_INT.
    pub gps: GpsRaw,
    /// GLOBAL_POSITION_INT.
    pub global: GlobalPosition,
    /// ADSB_VEHICLE.
    pub adsb: AdsbVehicle,
    /// The receiver's χ² and satellites (None when this tick's solve failed).
    pub receiver: Option<ReceiverDiagnostics>,
    /// The tick's time, µs.
    pub time_us: u64,
}

fn q_deg_e7(x: f64) -> f64 {
    (x * 1e7).round() / 1e7
}
fn q_mm(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}
fn q_cm(x: f64) -> f64 {
    (x * 1e2).round() / 1e2
}

/// A world observation as telemetry, quantised as MAVLink carries it
/// (degE7, mm, cm/s, centidegrees), with the frame's home altitude as MSL.
/// GPS_RAW_INT reports NO_FIX when this tick's solve failed (the world
/// holds the last good fix; a real receiver reports no fix).
pub fn telemetry_from_observation(obs: &Observation, frame: &LocalFrame) -> ObservedTelemetry {
    let time_us = (obs.t_s * 1e6).round().max(0.0) as u64;
    let fix_geo = frame.enu_to_geodetic(&obs.gnss.pos_enu_m);
    let (fix_type, receiver, sats) = match &obs.gnss.solve {
        Ok(f) => (
            FixType::Fix3d,
            Some(ReceiverDiagnostics {
                chi2: f.chi2,
                sats: f.sats,
            }),
            Some(f.sats.min(255) as u8),
        ),
        Err(_) => (FixType::NoFix, None, None),
    };
    let gps = GpsRaw {
        time_us,
        lat_deg: q_deg_e7(fix_geo.lat_rad.to_degrees()),
        lon_deg: q_deg_e7(fix_geo.lon_rad.to_degrees()),
        alt_msl_m: q_mm(fix_geo.alt_m),
        alt_ellipsoid_m: None,
        hdop: None,
        vdop: None,
        ground_speed_m_s: None,
        course_deg: None,
        fix_type,
        satellites_visible: sats,
        h_acc_m: None,
        v_acc_m: None,
        vel_acc_m_s: None,
        hdg_acc_deg: None,
    };
    let est_geo = frame.enu_to_geodetic(&obs.estimator.pos_enu_m);
    let v = obs.estimator.vel_enu_m_s;
    let global = GlobalPosition {
        time_boot_ms: (time_us / 1000).min(u64::from(u32::MAX)) as u32,
        lat_deg: q_deg_e7(est_geo.lat_rad.to_degrees()),
        lon_deg: q_deg_e7(est_geo.lon_rad.to_degrees()),
        alt_msl_m: q_mm(est_geo.alt_m),
        relative_alt_m: q_mm(est_geo.alt_m - frame.home.alt_m),
        vn_m_s: q_cm(v.y),
        ve_m_s: q_cm(v.x),
        vd_m_s: q_cm(-v.z),
        heading_deg: None,
    };
    let t = &obs.obstacle;
    let ob_geo = frame.enu_to_geodetic(&t.pos_enu_m);
    let adsb = AdsbVehicle {
        icao_address: t.icao_address,
        lat_deg: q_deg_e7(ob_geo.lat_rad.to_degrees()),
        lon_deg: q_deg_e7(ob_geo.lon_rad.to_degrees()),
        altitude_m: q_mm(ob_geo.alt_m),
        altitude_geometric: true,
        heading_deg: (t.heading_deg * 100.0).round() / 100.0,
        hor_velocity_m_s: q_cm(t.hor_speed_m_s),
        ver_velocity_m_s: q_cm(t.ver_speed_m_s),
        flags: 1 | 2 | 4 | 8,
        callsign: String::new(),
        squawk: 0,
        tslc_s: 0,
    };
    ObservedTelemetry {
        gps,
        global,
        adsb,
        receiver,
        time_us,
    }
}

/// Errors building a [`Monitor`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TickError {
    /// No detector was configured.
    #[error("monitor: at least one detector is needed")]
    NoDetectors,
    /// The primary detector index is out of range.
    #[error("monitor: primary detector {index} does not exist ({count} configured)")]
    PrimaryOutOfRange {
        /// The index asked for.
        index: usize,
        /// How many detectors there are.
        count: usize,
    },
    /// A configuration value is not finite or out of its domain.
    #[error("monitor: {name} = {value} is invalid ({requirement})")]
    InvalidConfig {
        /// Field name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        requirement: &'static str,
    },
}

/// The tick's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickConfig {
    /// Fly or watch.
    pub mode: Mode,
    /// Goal G, ENU metres.
    pub goal_enu_m: Vector3<f64>,
    /// Cruise speed C of the flow field, m/s.
    pub cruise_speed_m_s: f64,
    /// Speed the setpoint is clipped to, m/s.
    pub speed_limit_m_s: f64,
    /// Φ's scaling (the model's).
    pub state_scale: StateScale,
    /// Distance of the virtual obstacle behind the vehicle when there is no
    /// ADS-B track, metres.
    pub virtual_obstacle_range_m: f64,
    /// Radius of the virtual obstacle, metres.
    pub virtual_obstacle_radius_m: f64,
    /// Index of the detector whose first alarm latches the monitor.
    pub primary: usize,
}

impl TickConfig {
    /// The scenario's goal, cruise speed and speed limit; the model's
    /// scaling; the scenario's obstacle radius for the virtual obstacle;
    /// detector 0 primary.
    pub fn from_scenario(scenario: &Scenario, state_scale: StateScale, mode: Mode) -> Self {
        Self {
            mode,
            goal_enu_m: scenario.goal_enu_m,
            cruise_speed_m_s: scenario.cruise_speed_m_s,
            speed_limit_m_s: scenario.limits.speed_m_s,
            state_scale,
            virtual_obstacle_range_m: 100.0,
            virtual_obstacle_radius_m: scenario.obstacle.radius_m,
            primary: 0,
        }
    }

    fn validate(&self) -> Result<(), TickError> {
        let pos = |name, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(TickError::InvalidConfig {
                    name,
                    value: v,
                    requirement: "must be finite and > 0",
                })
            }
        };
        pos("cruise_speed_m_s", self.cruise_speed_m_s)?;
        pos("speed_limit_m_s", self.speed_limit_m_s)?;
        pos("virtual_obstacle_range_m", self.virtual_obstacle_range_m)?;
        pos("virtual_obstacle_radius_m", self.virtual_obstacle_radius_m)?;
        for (i, v) in self.goal_enu_m.iter().enumerate() {
            if !v.is_finite() {
                return Err(TickError::InvalidConfig {
                    name: ["goal_e_m", "goal_n_m", "goal_u_m"][i],
                    value: *v,
                    requirement: "must be finite",
                });
            }
        }
        Ok(())
    }
}

/// The scalar a detector watches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// The critic's value q_t (the paper's signal).
    Q,
    /// The position innovation |P̂_t − (P̂_{t−1} + dt·ū_{t−1})|, metres.
    Innovation,
    /// The critic's value increment Δq_t = q_t − q_{t−1} (NaN on the first
    /// processed tick). Beyond the paper: nominal q climbs steadily towards
    /// the goal, so its level is non-stationary while its increment is not.
    DeltaQ,
}

impl Signal {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Signal::Q => "q",
            Signal::Innovation => "innovation",
            Signal::DeltaQ => "delta_q",
        }
    }
}

/// One configured detector: a stable label, its signal, the detector.
pub struct DetectorSlot {
    /// Label in the decision log and tables (`bocpd`, `page_hinkley`, …).
    pub label: &'static str,
    /// What its `Sample::value` is.
    pub signal: Signal,
    /// The detector (also given the fix's [`GnssDiagnostics`]).
    pub detector: Box<dyn Detector + Send>,
}

impl std::fmt::Debug for DetectorSlot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DetectorSlot")
            .field("label", &self.label)
            .field("signal", &self.signal)
            .field("detector", &self.detector.name())
            .finish()
    }
}

impl DetectorSlot {
    /// A slot.
    pub fn new(label: &'static str, signal: Signal, detector: Box<dyn Detector + Send>) -> Self {
        Self {
            label,
            signal,
            detector,
        }
    }
}

/// Why a tick was skipped, or `Ok`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickStatus {
    /// Processed.
    Ok,
    /// GPS_RAW_INT had no 3-D fix.
    NoFix,
    /// The fix position was not finite.
    NonFiniteFix,
    /// Navigating on the estimator, but there is no (finite) estimator output.
    NoEstimator,
    /// Φ was not finite (e.g. a broken obstacle track).
    NonFiniteState,
    /// The networks refused Φ or returned a non-finite value.
    NonFiniteQ,
    /// `now_us` is before the previous tick's.
    TimeBackwards,
}

impl TickStatus {
    /// Stable snake-case name.
    pub fn name(self) -> &'static str {
        match self {
            TickStatus::Ok => "ok",
            TickStatus::NoFix => "no_fix",
            TickStatus::NonFiniteFix => "non_finite_fix",
            TickStatus::NoEstimator => "no_estimator",
            TickStatus::NonFiniteState => "non_finite_state",
            TickStatus::NonFiniteQ => "non_finite_q",
            TickStatus::TimeBackwards => "time_backwards",
        }
    }
}

/// One detector's part of a decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorReport {
    /// The slot's label.
    pub label: &'static str,
    /// Its signal.
    pub signal: Signal,
    /// This tick's verdict (alarm, skipped, diagnostics).
    pub verdict: Verdict,
    /// Latched since its first alarm.
    pub latched: bool,
    /// This tick is its first alarm.
    pub first_alarm: bool,
    /// Time of its first alarm, µs.
    pub first_alarm_us: Option<u64>,
}

/// Everything one tick decided (the decision log's line).
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// The tick's time, µs.
    pub t_us: u64,
    /// Ticks since the monitor was built (skipped ones included).
    pub tick: u64,
    /// Ok or why skipped.
    pub status: TickStatus,
    /// The position navigated on.
    pub nav: NavSource,
    /// The ADS-B track was missing and the virtual obstacle stood in.
    pub virtual_obstacle: bool,
    /// Φ_t (scaled), when computed.
    pub phi: Option<[f32; STATE_DIM]>,
    /// a_t = μ(Φ_t) in tanh units.
    pub action: Option<[f32; ACTION_DIM]>,
    /// The flow-field velocity for a_t, ENU m/s (proposed in watch mode).
    pub velocity_enu_m_s: Option<[f64; 3]>,
    /// The setpoint to send, ENU m/s (fly mode, until the autopilot takes over).
    pub setpoint_enu_m_s: Option<[f64; 3]>,
    /// q_t = Q(Φ_t, a_t).
    pub q: Option<f64>,
    /// The position innovation, metres, when the previous tick gives context.
    pub innovation_m: Option<f64>,
    /// Per detector, in configuration order.
    pub detectors: Vec<DetectorReport>,
    /// The monitor's latched alarm.
    pub alarm: bool,
    /// This tick latched it.
    pub first_alarm: bool,
    /// The response machine's state after this tick.
    pub response: ResponseState,
    /// What the shell must do now.
    pub actions: Vec<ResponseAction>,
}

impl Decision {
    fn empty() -> Self {
        Self {
            t_us: 0,
            tick: 0,
            status: TickStatus::Ok,
            nav: NavSource::Gnss,
            virtual_obstacle: false,
            phi: None,
            action: None,
            velocity_enu_m_s: None,
            setpoint_enu_m_s: None,
            q: None,
            innovation_m: None,
            detectors: Vec::new(),
            alarm: false,
            first_alarm: false,
            response: ResponseState::Idle,
            actions: Vec::new(),
        }
    }

    /// The report of the detector labelled `label`.
    pub fn detector(&self, label: &str) -> Option<&DetectorReport> {
        self.detectors.iter().find(|d| d.label == label)
    }

    /// Append this decision as one JSON line (fixed field order) to `out`.
    ///
    /// # Errors
    /// Only if serialisation fails (it does not for these types).
    pub fn write_json(&self, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
        serde_json::to_writer(&mut *out, self)?;
        out.push(b'\n');
        Ok(())
    }
}

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn arr3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

impl serde::Serialize for Decision {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("t_us", &self.t_us)?;
        m.serialize_entry("tick", &self.tick)?;
        m.serialize_entry("status", self.status.name())?;
        m.serialize_entry("nav", self.nav.name())?;
        m.serialize_entry("virtual_obstacle", &self.virtual_obstacle)?;
        m.serialize_entry("phi", &self.phi)?;
        m.serialize_entry("action", &self.action)?;
        m.serialize_entry("velocity_enu_m_s", &self.velocity_enu_m_s)?;
        m.serialize_entry("setpoint_enu_m_s", &self.setpoint_enu_m_s)?;
        m.serialize_entry("q", &self.q)?;
        m.serialize_entry("innovation_m", &self.innovation_m)?;
        m.serialize_entry("detectors", &Reports(&self.detectors))?;
        m.serialize_entry("alarm", &self.alarm)?;
        m.serialize_entry("first_alarm", &self.first_alarm)?;
        m.serialize_entry("response", self.response.name())?;
        m.serialize_entry("actions", &Actions(&self.actions))?;
        m.end()
    }
}

struct Reports<'a>(&'a [DetectorReport]);
impl serde::Serialize for Reports<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(self.0.len()))?;
        for r in self.0 {
            seq.serialize_element(&Report(r))?;
        }
        seq.end()
    }
}

struct Report<'a>(&'a DetectorReport);
impl serde::Serialize for Report<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let r = self.0;
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("name", r.label)?;
        m.serialize_entry("signal", r.signal.name())?;
        m.serialize_entry("alarm", &r.verdict.alarm)?;
        m.serialize_entry("latched", &r.latched)?;
        m.serialize_entry("first_alarm_us", &r.first_alarm_us)?;
        m.serialize_entry(
            "skipped",
            &r.verdict.skipped.map(|k| match k {
                SkipReason::NonFinite => "non_finite",
                SkipReason::MissingDiagnostics => "missing_diagnostics",
            }),
        )?;
        match r.verdict.diagnostics {
            Diagnostics::Bocpd {
                map_run_length,
                map_prob,
                support,
                steps,
            } => {
                m.serialize_entry("map_run_length", &map_run_length)?;
                m.serialize_entry("map_prob", &map_prob)?;
                m.serialize_entry("support", &support)?;
                m.serialize_entry("steps", &steps)?;
            }
            Diagnostics::PageHinkley {
                test_increase,
                test_decrease,
                mean,
            } => {
                m.serialize_entry("test_increase", &test_increase)?;
                m.serialize_entry("test_decrease", &test_decrease)?;
                m.serialize_entry("mean", &mean)?;
            }
            Diagnostics::Threshold {
                chi2,
                chi2_limit,
                innovation_m,
                innovation_limit_m,
                chi2_alarm,
                innovation_alarm,
            } => {
                m.serialize_entry("chi2", &chi2)?;
                m.serialize_entry("chi2_limit", &chi2_limit)?;
                m.serialize_entry("innovation_m", &innovation_m)?;
                m.serialize_entry("innovation_limit_m", &innovation_limit_m)?;
                m.serialize_entry("chi2_alarm", &chi2_alarm)?;
                m.serialize_entry("innovation_alarm", &innovation_alarm)?;
            }
            Diagnostics::LstmAe { error, threshold } => {
                m.serialize_entry("error", &error)?;
                m.serialize_entry("threshold", &threshold)?;
            }
            Diagnostics::None => {}
        }
        m.end()
    }
}

struct Actions<'a>(&'a [ResponseAction]);
impl serde::Serialize for Actions<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(self.0.len()))?;
        for a in self.0 {
            seq.serialize_element(a)?;
        }
        seq.end()
    }
}

/// The monitor: the agent's networks, the detectors, the latch and the
/// response machine, plus the little state the next tick needs.
#[derive(Debug)]
pub struct Monitor {
    cfg: TickConfig,
    policy: AgentPolicy,
    slots: Vec<DetectorSlot>,
    response: Response,
    latched: bool,
    first_alarm_us: Option<u64>,
    slot_first_alarm_us: Vec<Option<u64>>,
    /// Time of the last tick that was not going backwards.
    last_t_us: Option<u64>,
    /// Time of the last processed fix (the innovation's dt).
    prev_t_us: Option<u64>,
    prev_fix_enu_m: Option<Vector3<f64>>,
    prev_vel_enu_m_s: Option<Vector3<f64>>,
    prev_q: Option<f64>,
    ticks: u64,
    decision: Decision,
}

impl Monitor {
    /// A monitor with these networks, detectors and response policy.
    ///
    /// # Errors
    /// [`TickError`] for no detectors, a primary index out of range or an
    /// invalid configuration value.
    pub fn new(
        cfg: TickConfig,
        policy: AgentPolicy,
        detectors: Vec<DetectorSlot>,
        response: Policy,
    ) -> Result<Self, TickError> {
        cfg.validate()?;
        if detectors.is_empty() {
            return Err(TickError::NoDetectors);
        }
        if cfg.primary >= detectors.len() {
            return Err(TickError::PrimaryOutOfRange {
                index: cfg.primary,
                count: detectors.len(),
            });
        }
        let n = detectors.len();
        let mut decision = Decision::empty();
        decision.detectors.reserve(n);
        decision.actions.reserve(4);
        Ok(Self {
            cfg,
            policy,
            slots: detectors,
            response: Response::new(response),
            latched: false,
            first_alarm_us: None,
            slot_first_alarm_us: vec![None; n],
            last_t_us: None,
            prev_t_us: None,
            prev_fix_enu_m: None,
            prev_vel_enu_m_s: None,
            prev_q: None,
            ticks: 0,
            decision,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TickConfig {
        &self.cfg
    }

    /// The detector labels, in order.
    pub fn labels(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.slots.iter().map(|s| s.label)
    }

    /// Has the alarm latched?
    pub fn latched(&self) -> bool {
        self.latched
    }

    /// Time of the latching alarm, µs.
    pub fn first_alarm_us(&self) -> Option<u64> {
        self.first_alarm_us
    }

    /// The response machine.
    pub fn response(&self) -> &Response {
        &self.response
    }

    /// The position the next tick navigates on.
    pub fn nav_source(&self) -> NavSource {
        if self.response.navigate_on_estimator() {
            NavSource::Estimator
        } else {
            NavSource::Gnss
        }
    }

    /// The last decision.
    pub fn decision(&self) -> &Decision {
        &self.decision
    }

    /// Back to the freshly built state (a new flight): detectors reset,
    /// latch cleared, response idle.
    pub fn reset(&mut self) {
        for s in &mut self.slots {
            s.detector.reset();
        }
        self.response.reset();
        self.latched = false;
        self.first_alarm_us = None;
        self.slot_first_alarm_us.iter_mut().for_each(|t| *t = None);
        self.last_t_us = None;
        self.prev_t_us = None;
        self.prev_fix_enu_m = None;
        self.prev_vel_enu_m_s = None;
        self.prev_q = None;
        self.ticks = 0;
        self.decision = Decision::empty();
    }

    /// Feed back the command protocol's outcome for `command` (from the
    /// shell's [`crate::link::command::CommandTracker`]). Returns what the
    /// shell must do next (escalation), also kept in
    /// [`Monitor::decision`]`().actions` until the next tick.
    pub fn on_command_outcome(&mut self, command: &Command, outcome: Outcome) -> &[ResponseAction] {
        self.decision.actions.clear();
        self.response
            .on_outcome(command, outcome, &mut self.decision.actions);
        self.decision.response = self.response.state();
        &self.decision.actions
    }

    /// One tick at `now_us` with `inputs`.
    pub fn tick(&mut self, now_us: u64, inputs: &TickInputs) -> &Decision {
        let d = &mut self.decision;
        d.t_us = now_us;
        d.tick = self.ticks;
        self.ticks += 1;
        d.status = TickStatus::Ok;
        d.nav = if self.response.navigate_on_estimator() {
            NavSource::Estimator
        } else {
            NavSource::Gnss
        };
        d.virtual_obstacle = false;
        d.phi = None;
        d.action = None;
        d.velocity_enu_m_s = None;
        d.setpoint_enu_m_s = None;
        d.q = None;
        d.innovation_m = None;
        d.detectors.clear();
        d.first_alarm = false;
        d.actions.clear();
        d.alarm = self.latched;
        d.response = self.response.state();

        let status = self.compute(now_us, inputs);
        let d = &mut self.decision;
        d.status = status;
        if status != TickStatus::Ok && status != TickStatus::TimeBackwards {
            // No fix context for the next innovation.
            self.prev_fix_enu_m = None;
        }
        d.alarm = self.latched;
        d.response = self.response.state();
        &self.decision
    }

    fn compute(&mut self, now_us: u64, inputs: &TickInputs) -> TickStatus {
        if self.last_t_us.is_some_and(|p| now_us < p) {
            return TickStatus::TimeBackwards;
        }
        self.last_t_us = Some(now_us);
        let Some(fix) = inputs.fix else {
            return TickStatus::NoFix;
        };
        if !finite3(&fix.pos_enu_m) {
            return TickStatus::NonFiniteFix;
        }
        let estimator = inputs
            .estimator
            .filter(|e| finite3(&e.pos_enu_m) && finite3(&e.vel_enu_m_s));
        let nav_pos = match self.decision.nav {
            NavSource::Gnss => fix.pos_enu_m,
            NavSource::Estimator => match estimator {
                Some(e) => e.pos_enu_m,
                None => return TickStatus::NoEstimator,
            },
        };
        let goal = self.cfg.goal_enu_m;
        let obstacle = match inputs.obstacle {
            Some(o) => o,
            None => {
                self.decision.virtual_obstacle = true;
                let back = nav_pos - goal;
                let n = back.norm();
                let dir = if n > 1e-9 && n.is_finite() {
                    back / n
                } else {
                    Vector3::new(-1.0, 0.0, 0.0)
                };
                ObstacleInput {
                    pos_enu_m: nav_pos
                        + dir
                            * (self.cfg.virtual_obstacle_range_m
                                + self.cfg.virtual_obstacle_radius_m),
                    vel_enu_m_s: Vector3::zeros(),
                    radius_m: self.cfg.virtual_obstacle_radius_m,
                }
            }
        };
        let phi = build_state(
            &nav_pos,
            &obstacle.pos_enu_m,
            &obstacle.vel_enu_m_s,
            obstacle.radius_m,
            &goal,
            &self.cfg.state_scale,
        );
        if !phi.iter().all(|x| x.is_finite()) {
            return TickStatus::NonFiniteState;
        }
        self.decision.phi = Some(phi);
        let Ok((a, q)) = self.policy.act_and_q(&phi) else {
            return TickStatus::NonFiniteQ;
        };
        if !(q.is_finite() && a.iter().all(|x| x.is_finite())) {
            return TickStatus::NonFiniteQ;
        }
        let q = f64::from(q);
        self.decision.action = Some(a);
        self.decision.q = Some(q);
        let v = flow::velocity(
            &FlowInputs {
                pos_enu_m: nav_pos,
                goal_enu_m: goal,
                obstacle_pos_enu_m: obstacle.pos_enu_m,
                obstacle_vel_enu_m_s: obstacle.vel_enu_m_s,
                obstacle_radius_m: obstacle.radius_m,
                cruise_speed_m_s: self.cfg.cruise_speed_m_s,
                speed_limit_m_s: self.cfg.speed_limit_m_s,
            },
            &flow_params(&a),
        );
        let v = if finite3(&v) { v } else { Vector3::zeros() };
        self.decision.velocity_enu_m_s = Some(arr3(&v));
        let setpoint =
            (self.cfg.mode == Mode::Fly && !self.response.autopilot_in_control()).then_some(v);
        self.decision.setpoint_enu_m_s = setpoint.as_ref().map(arr3);

        // The innovation against the previous fix and velocity.
        let dt_s = self
            .prev_t_us
            .map_or(0.0, |p| now_us.saturating_sub(p) as f64 * 1e-6);
        let receiver = fix.receiver.filter(|r| r.chi2.is_finite());
        let g = GnssDiagnostics {
            chi2: receiver.map_or(0.0, |r| r.chi2),
            sats: receiver.map_or(0, |r| r.sats),
            fix_enu_m: arr3(&fix.pos_enu_m),
            prev_fix_enu_m: self.prev_fix_enu_m.as_ref().map(arr3),
            prev_cmd_vel_enu_m_s: self.prev_vel_enu_m_s.as_ref().map(arr3),
            dt_s,
        };
        let innovation = if dt_s > 0.0 {
            SignalThreshold::innovation_m(&g)
        } else {
            None
        };
        self.decision.innovation_m = innovation;

        let mut primary_fired = false;
        for (i, slot) in self.slots.iter_mut().enumerate() {
            let value = match slot.signal {
                Signal::Q => q,
                Signal::Innovation => innovation.unwrap_or(f64::NAN),
                Signal::DeltaQ => self.prev_q.map_or(f64::NAN, |p| q - p),
            };
            let verdict = slot.detector.update(&Sample {
                value,
                gnss: Some(g),
            });
            let first = verdict.alarm && self.slot_first_alarm_us[i].is_none();
            if first {
                self.slot_first_alarm_us[i] = Some(now_us);
            }
            if first && i == self.cfg.primary {
                primary_fired = true;
            }
            self.decision.detectors.push(DetectorReport {
                label: slot.label,
                signal: slot.signal,
                verdict,
                latched: self.slot_first_alarm_us[i].is_some(),
                first_alarm: first,
                first_alarm_us: self.slot_first_alarm_us[i],
            });
        }
        if primary_fired && !self.latched {
            self.latched = true;
            self.first_alarm_us = Some(now_us);
            self.decision.first_alarm = true;
            let reason = self
                .decision
                .detectors
                .get(self.cfg.primary)
                .map_or_else(String::new, alarm_reason);
            self.response.on_alarm(&reason, &mut self.decision.actions);
        }

        self.prev_t_us = Some(now_us);
        self.prev_q = Some(q);
        self.prev_fix_enu_m = Some(fix.pos_enu_m);
        self.prev_vel_enu_m_s = setpoint.or(estimator.map(|e| e.vel_enu_m_s));
        TickStatus::Ok
    }
}

/// A short reason for the alarm's STATUSTEXT (≤ 50 bytes with the prefix
/// is not required: the encoder chunks).
fn alarm_reason(r: &DetectorReport) -> String {
    match r.verdict.diagnostics {
        Diagnostics::Bocpd { map_run_length, .. } => {
            format!(
                "{} on {}, run length {map_run_length}",
                r.label,
                r.signal.name()
            )
        }
        Diagnostics::Threshold {
            chi2_alarm,
            innovation_m,
            ..
        } => {
            if chi2_alarm {
                format!("{} chi2", r.label)
            } else {
                format!(
                    "{} innovation {:.1} m",
                    r.label,
                    innovation_m.unwrap_or(0.0)
                )
            }
        }
        _ => format!("{} on {}", r.label, r.signal.name()),
    }
}

/// BOCPD's constant hazard in the paper's configuration (the paper gives no
/// value; 1/100 per tick = an expected run of 20 s at 5 Hz).
pub const PAPER_HAZARD: f64 = 0.01;
/// BOCPD's alarm threshold τ on the MAP run length (l̂_t ≤ τ).
pub const PAPER_TAU: u64 = 10;
/// Ticks before BOCPD may alarm.
pub const PAPER_WARMUP: u64 = 50;

/// The paper's BOCPD on q (Algorithm 1): Gaussian, known observation
/// variance σ0², prior N(μ0, σ0²) on the mean with μ0, σ0 from the model's
/// nominal calibration, hazard [`PAPER_HAZARD`], alarm l̂_t ≤ [`PAPER_TAU`]
/// after [`PAPER_WARMUP`] ticks.
///
/// # Errors
/// [`crate::detect::DetectError`] if the calibration's numbers are invalid.
pub fn paper_bocpd(
    cal: &crate::agent::Calibration,
) -> Result<crate::detect::bocpd::BocpdGaussian, crate::detect::DetectError> {
    let var = cal.sigma0 * cal.sigma0;
    crate::detect::Bocpd::new(
        crate::detect::GaussianKnownVariance::new(cal.mu0, var, var)?,
        crate::detect::bocpd::BocpdConfig {
            hazard: PAPER_HAZARD,
            tau: PAPER_TAU,
            warmup: PAPER_WARMUP,
            ..crate::detect::bocpd::BocpdConfig::default()
        },
    )
}

/// The shipped model's q calibration (model.json) that the `bocpd_dq`
/// constants below were measured against.
pub const SHIPPED_Q_MU0: f64 = -20.503331496370592;
/// Nominal Δq mean of the shipped model: `driftguard eval` on 200 nominal
/// calibration flights (docs/results/config.json, `tuning.mu0`).
pub const SHIPPED_DQ_MU0: f64 = 0.2702034032253802;
/// Nominal Δq standard deviation (same run, `tuning.sigma0`).
pub const SHIPPED_DQ_SIGMA0: f64 = 0.20738191541362924;
/// Hazard chosen for `bocpd_dq` on calibration seeds (same run).
pub const SHIPPED_DQ_HAZARD: f64 = 1e-3;
/// Label of the detector that should drive the response with the shipped
/// model: the paper's `bocpd` on q never alarms on it (q's level is not
/// stationary), `bocpd_dq` does (docs/results/metrics.md).
pub const SHIPPED_PRIMARY: &str = "bocpd_dq";

/// BOCPD on Δq_t with the constants measured for the shipped model, or
/// `None` when `cal` is not the shipped model's calibration (then run
/// `driftguard eval` on that model and build it from its tuning).
///
/// # Errors
/// [`crate::detect::DetectError`] (not for the shipped constants).
pub fn shipped_bocpd_dq(
    cal: &crate::agent::Calibration,
) -> Result<Option<crate::detect::bocpd::BocpdGaussian>, crate::detect::DetectError> {
    if cal.mu0.to_bits() != SHIPPED_Q_MU0.to_bits() {
        return Ok(None);
    }
    let var = SHIPPED_DQ_SIGMA0 * SHIPPED_DQ_SIGMA0;
    Ok(Some(crate::detect::Bocpd::new(
        crate::detect::GaussianKnownVariance::new(SHIPPED_DQ_MU0, var, var)?,
        crate::detect::bocpd::BocpdConfig {
            hazard: SHIPPED_DQ_HAZARD,
            tau: PAPER_TAU,
            warmup: PAPER_WARMUP,
            ..crate::detect::bocpd::BocpdConfig::default()
        },
    )?))
}

/// The standard detector set: `bocpd` (the paper's, on q), `page_hinkley`
/// (River defaults, on q), `threshold` (χ² + 5σ innovation gate with
/// σ = 1 m), then `bocpd_dq` (on Δq, only when `cal` is the shipped
/// model's, see [`shipped_bocpd_dq`]) and, when given, `lstm_ae` (on q).
/// Find the primary's index with [`detector_index`] (e.g.
/// [`SHIPPED_PRIMARY`]); index 0 is the paper's `bocpd`.
///
/// # Errors
/// [`crate::detect::DetectError`] if a detector's parameters are invalid.
pub fn standard_detectors(
    cal: &crate::agent::Calibration,
    lstm_ae: Option<crate::detect::lstm_ae::LstmAe>,
) -> Result<Vec<DetectorSlot>, crate::detect::DetectError> {
    use crate::detect::{PageHinkley, ThresholdConfig, page_hinkley::PageHinkleyConfig};
    let mut v = vec![
        DetectorSlot::new("bocpd", Signal::Q, Box::new(paper_bocpd(cal)?)),
        DetectorSlot::new(
            "page_hinkley",
            Signal::Q,
            Box::new(PageHinkley::new(PageHinkleyConfig::default())?),
        ),
        DetectorSlot::new(
            "threshold",
            Signal::Innovation,
            Box::new(SignalThreshold::new(ThresholdConfig::default())?),
        ),
    ];
    if let Some(d) = shipped_bocpd_dq(cal)? {
        v.push(DetectorSlot::new("bocpd_dq", Signal::DeltaQ, Box::new(d)));
    }
    if let Some(l) = lstm_ae {
        v.push(DetectorSlot::new("lstm_ae", Signal::Q, Box::new(l)));
    }
    Ok(v)
}

/// The index of the detector labelled `label`.
pub fn detector_index(slots: &[DetectorSlot], label: &str) -> Option<usize> {
    slots.iter().position(|s| s.label == label)
}
