//! The companion's inertial reference: strapdown mechanisation of the IMU
//! rotated by the autopilot's ATTITUDE, a loosely coupled error-state Kalman
//! filter (ESKF) aided by GNSS and baro, a bounded ring buffer of states and raw
//! samples, the rollback that re-propagates the buffered IMU without the
//! GNSS updates after a change point, and the unaided copies of the filter
//! ([`Shadow`]) the `ins` check compares the fixes with. Pure and synchronous:
//! time is an argument (u64 µs), no I/O, no allocation after [`NavFilter::new`].
//!
//! Files: `state.rs` (the state, the error-state layout and the reports; the only
//! place the offsets of δx in P are defined, read elsewhere through
//! [`NavState`]'s accessors), `strapdown.rs` (mechanisation and process model),
//! `filter/` (the filter: prediction, `update.rs` the measurement updates,
//! `rollback.rs`), `shadow.rs`, `ring.rs`, `config.rs`.
//!
//! References (section numbers, `docs/nav.md` has the full design):
//! Groves, *Principles of GNSS, Inertial, and Multisensor Integrated Navigation
//! Systems*, 2nd ed., 2013: ch. 5 (local-navigation-frame mechanisation), ch. 14
//! (loosely coupled INS/GNSS), ch. 3 (Kalman filter); Solà, *Quaternion
//! kinematics for the error-state Kalman filter*, 2017, §5–6 (error state,
//! injection, reset).
//!
//! Frames: navigation frame local ENU (m, m/s; origin the GNSS home). IMU
//! specific force in body FRD (at rest level it reads (0, 0, −g)), attitude
//! Z-Y-X Euler of FRD w.r.t. NED. The mechanisation (Groves §5.4, flat local
//! frame, no Coriolis/transport rate):
//!
//! - a = T_enu←ned · C_ned←frd · f − J·ε − b_a + g_enu, g_enu = (0, 0, −9.80665),
//!   J the Jacobian of the rotated force in the published Euler angles
//!   ([`specific_force_and_jacobian`])
//! - p ← p + v·dt + ½·a·dt², v ← v + a·dt (exact for a piecewise-constant a)
//!
//! Nominal state x = (p, v, b_a, b_baro, ε) with b_a in the **level ENU frame**
//! (the simulator's bias is level-fixed; a yawing real vehicle wants a body-frame
//! bias, see `docs/nav.md`) and ε the published attitude's constant error (roll,
//! pitch, yaw; `docs/nav.md`, "Attitude error"). Error state
//! δx = [δp, δv, δb_a, δb_baro, δε] (13), covariance P (13×13). Measurements:
//! GNSS position (and velocity), baro height via the ISA troposphere model (ICAO
//! Doc 7488). Invariants: the state and P are
//! finite after every call (a non-finite result is refused, typed error, state
//! untouched); rejected inputs leave the filter exactly as it was.

mod config;
mod filter;
mod ring;
mod shadow;
mod state;
mod strapdown;

#[cfg(test)]
mod sim;
#[cfg(test)]
mod tests;

pub use config::NavConfig;
pub use filter::{NavFilter, Snapshot, isa_height_m};
pub use ring::Ring;
pub use shadow::{AttitudeSigma, Shadow};
pub use state::{BaroReport, Cov, GnssReport, ImuStep, Innovation, N_ERR, NavState, Rollback};
pub use strapdown::{
    G0_M_S2, dcm_ned_frd, ned_to_enu, specific_force_and_jacobian, specific_force_enu,
};

use nalgebra::Vector3;

/// One IMU sample (MAVLink HIGHRES_IMU + ATTITUDE at the same stamp).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Stamp, µs; the sample's specific force holds over (previous stamp, t].
    pub t_us: u64,
    /// f: specific force in body FRD, m/s² (level at rest: (0, 0, −9.80665)).
    pub specific_force_frd_m_s2: Vector3<f64>,
    /// φ: roll of FRD w.r.t. NED, rad.
    pub roll_rad: f64,
    /// θ: pitch, rad.
    pub pitch_rad: f64,
    /// ψ: yaw (heading from north, clockwise), rad.
    pub yaw_rad: f64,
}

/// One GNSS fix (GPS_RAW_INT converted to local ENU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnssFix {
    /// Stamp, µs. Applied to the state at the filter's time (feed the IMU up to
    /// the fix first).
    pub t_us: u64,
    /// Position, ENU m.
    pub pos_enu_m: Vector3<f64>,
    /// Velocity, ENU m/s, if the receiver gave one.
    pub vel_enu_m_s: Option<Vector3<f64>>,
    /// 1σ horizontal position accuracy (h_acc), m; floored by the config.
    pub h_acc_m: f64,
    /// 1σ vertical position accuracy (v_acc), m; floored.
    pub v_acc_m: f64,
    /// 1σ speed accuracy (vel_acc), m/s, applied per axis; floored.
    pub vel_acc_m_s: f64,
}

/// One baro sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroSample {
    /// Stamp, µs.
    pub t_us: u64,
    /// Static pressure, hPa.
    pub pressure_hpa: f64,
}

/// Errors of the navigation filter; on every error the filter is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum NavError {
    /// A config field is not finite and positive (or absurdly large).
    #[error("invalid nav config field `{field}`")]
    InvalidConfig {
        /// The field's name.
        field: &'static str,
    },
    /// An input carried NaN or ±inf.
    #[error("non-finite {what}")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// An accuracy was negative or non-finite.
    #[error("invalid accuracy {what} = {value}")]
    InvalidAccuracy {
        /// Which accuracy.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// A pressure was not positive.
    #[error("invalid pressure {hpa} hPa")]
    InvalidPressure {
        /// The pressure, hPa.
        hpa: f64,
    },
    /// The filter has not been initialised from a fix.
    #[error("navigation filter not initialised")]
    NotInitialised,
    /// An IMU stamp not after the filter's time (dt ≤ 0).
    #[error("IMU sample at {t_us} µs is not after the filter time {filter_us} µs")]
    NotAfter {
        /// The sample's stamp, µs.
        t_us: u64,
        /// The filter's time, µs.
        filter_us: u64,
    },
    /// S was not positive definite (or the NIS not finite).
    #[error("innovation covariance not positive definite")]
    SingularInnovation,
    /// The update would have produced a non-finite state; it was refused.
    #[error("update refused: non-finite result")]
    Diverged,
    /// No buffered state can be re-propagated.
    #[error("no buffered state to roll back to")]
    NoBufferedState,
}
