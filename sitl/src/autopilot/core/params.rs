//! The parameter protocol, answered as ArduPilot's `GCS_Param.cpp` answers it:
//! PARAM_REQUEST_LIST → every parameter as PARAM_VALUE with `param_count` and its
//! `param_index`; PARAM_REQUEST_READ by index (`param_index` ≥ 0) or by name
//! (`param_index` = −1) → one PARAM_VALUE carrying the request's index (−1 for a
//! read by name); PARAM_SET → the stored value echoed in a PARAM_VALUE with index
//! −1. An unknown name or index gets no answer at all (ArduPilot sends nothing; a
//! client times out), and a PARAM_SET of an unknown name changes nothing.
//!
//! The table ([`Params::arducopter_extnav`]) holds the EKF3 source and
//! external-navigation parameters a GNSS fallback depends on, under ArduCopter
//! 4.5's names and types, set as a vehicle correctly configured for driftguard's
//! `extnav` fallback (the README's "Connecting to a real autopilot"): source set 1
//! GNSS (EK3_SRC1_* = 3 / 3 / 1 / 3 / 1), source set 2 ExternalNav
//! (EK3_SRC2_POSXY = 6, VELXY = 6, POSZ = 1 baro, VELZ = 0, YAW = 1 compass),
//! EK3_SRC_OPTIONS = 0 (FuseAllVelocities cleared), VISO_TYPE = 1 (MAVLink). Values
//! live as long as the SITL runs and change only by PARAM_SET; nothing is saved.
//! Of these, the estimator obeys VISO_TYPE and EK3_SRC2_POSXY: with VISO_TYPE = 0
//! or EK3_SRC2_POSXY ≠ 6 the companion's ODOMETRY / VISION_* are ignored and
//! source set 2 dead-reckons (see `estimator`); the others are reported only.
//!
//! Values are stored as ArduPilot stores them: integer types rounded to the nearest
//! integer and clamped to the type's range, REAL32 as given; a non-finite value is
//! refused (the old value is echoed). ArduPilot's values go out as floats cast from
//! the type (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST), never bytewise.
//!
//! As PX4 ([`Params::px4_extnav`], see `ekf2`), the same protocol carries PX4's
//! names and types (INT32 and REAL32 only) in PX4's bytewise encoding
//! (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, PX4's `mavlink_parameters.cpp`):
//! an INT32's two's-complement bits travel in the float field unchanged, both in
//! PARAM_VALUE and in PARAM_SET (a PARAM_SET of an INT32 is read bytewise whatever
//! type the client names, as PX4 reads it by the parameter's own type).

use super::Autopilot;
use super::messages::{self, MavMessage};
use mavlink::dialects::all as dialect;

/// A parameter's storage type (ArduPilot's `ap_var_type` as MAV_PARAM_TYPE).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamType {
    /// AP_Int8.
    Int8,
    /// AP_Int16.
    Int16,
    /// AP_Int32.
    Int32,
    /// AP_Float.
    Real32,
}

impl ParamType {
    /// The MAV_PARAM_TYPE on the wire.
    pub fn mav(self) -> dialect::MavParamType {
        use dialect::MavParamType as T;
        match self {
            ParamType::Int8 => T::MAV_PARAM_TYPE_INT8,
            ParamType::Int16 => T::MAV_PARAM_TYPE_INT16,
            ParamType::Int32 => T::MAV_PARAM_TYPE_INT32,
            ParamType::Real32 => T::MAV_PARAM_TYPE_REAL32,
        }
    }

    /// `x` as this type stores it (None: not finite).
    fn store(self, x: f32) -> Option<f32> {
        if !x.is_finite() {
            return None;
        }
        let clamp = |lo: f64, hi: f64| Some(f64::from(x).round().clamp(lo, hi) as f32);
        match self {
            ParamType::Int8 => clamp(f64::from(i8::MIN), f64::from(i8::MAX)),
            ParamType::Int16 => clamp(f64::from(i16::MIN), f64::from(i16::MAX)),
            ParamType::Int32 => clamp(f64::from(i32::MIN), f64::from(i32::MAX)),
            ParamType::Real32 => Some(x),
        }
    }
}

/// How values travel in the float `param_value` field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamEncoding {
    /// Cast to float (ArduPilot).
    CCast,
    /// The value's own bytes (PX4): an integer's bits reinterpreted as a float.
    Bytewise,
}

/// One parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Name, at most 16 characters.
    pub name: &'static str,
    /// Storage type.
    pub ty: ParamType,
    /// Current value.
    pub value: f32,
}

/// The autopilot's parameters, in a fixed order (their indices).
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    list: Vec<Param>,
    encoding: ParamEncoding,
}

/// The default table: (name, type, value) of a vehicle configured for the
/// `extnav` fallback. Stream rates SR0_* are ArduCopter's defaults (0: nothing
/// streams until a ground station asks).
const DEFAULTS: [(&str, ParamType, f32); 32] = {
    use ParamType::{Int8 as I8, Int16 as I16, Real32 as F};
    [
        ("AHRS_EKF_TYPE", I8, 3.0),
        ("EK2_ENABLE", I8, 0.0),
        ("EK3_ENABLE", I8, 1.0),
        ("EK3_SRC1_POSXY", I8, 3.0),
        ("EK3_SRC1_VELXY", I8, 3.0),
        ("EK3_SRC1_POSZ", I8, 1.0),
        ("EK3_SRC1_VELZ", I8, 3.0),
        ("EK3_SRC1_YAW", I8, 1.0),
        ("EK3_SRC2_POSXY", I8, 6.0),
        ("EK3_SRC2_VELXY", I8, 6.0),
        ("EK3_SRC2_POSZ", I8, 1.0),
        ("EK3_SRC2_VELZ", I8, 0.0),
        ("EK3_SRC2_YAW", I8, 1.0),
        ("EK3_SRC_OPTIONS", I16, 0.0),
        ("GPS_TYPE", I8, 1.0),
        ("GUID_TIMEOUT", F, 3.0),
        ("SR0_ADSB", I16, 0.0),
        ("SR0_EXTRA1", I16, 0.0),
        ("SR0_EXTRA2", I16, 0.0),
        ("SR0_EXTRA3", I16, 0.0),
        ("SR0_EXT_STAT", I16, 0.0),
        ("SR0_POSITION", I16, 0.0),
        ("SR0_RAW_SENS", I16, 0.0),
        ("SYSID_THISMAV", I16, 1.0),
        ("VISO_DELAY_MS", I16, 10.0),
        ("VISO_ORIENT", I8, 0.0),
        ("VISO_POS_M_NSE", F, 0.2),
        ("VISO_POS_X", F, 0.0),
        ("VISO_POS_Y", F, 0.0),
        ("VISO_POS_Z", F, 0.0),
        ("VISO_QUAL_MIN", I8, 0.0),
        ("VISO_TYPE", I8, 1.0),
    ]
};

impl Params {
    /// ArduCopter's EKF3 / ExternalNav parameters, set for the `extnav` fallback
    /// (see the module documentation), with SYSID_THISMAV = `system_id`.
    pub fn arducopter_extnav(system_id: u8) -> Params {
        let list = DEFAULTS
            .iter()
            .map(|&(name, ty, value)| Param {
                name,
                ty,
                value: if name == "SYSID_THISMAV" {
                    f32::from(system_id)
                } else {
                    value
                },
            })
            .collect();
        Params {
            list,
            encoding: ParamEncoding::CCast,
        }
    }

    /// A table of `(name, type, value)` in that order, sent with `encoding`.
    pub(super) fn from_table(
        table: &[(&'static str, ParamType, f32)],
        encoding: ParamEncoding,
    ) -> Params {
        let list = table
            .iter()
            .map(|&(name, ty, value)| Param { name, ty, value })
            .collect();
        Params { list, encoding }
    }

    /// How values travel on the wire.
    pub fn encoding(&self) -> ParamEncoding {
        self.encoding
    }

    /// The value a PARAM_SET's `param_value` carries for parameter `ty`: the float
    /// itself (C cast, or a REAL32), or an integer's bits (bytewise).
    fn decode(&self, ty: ParamType, wire: f32) -> f32 {
        match (self.encoding, ty) {
            (ParamEncoding::Bytewise, ParamType::Int8 | ParamType::Int16 | ParamType::Int32) => {
                wire.to_bits() as i32 as f32
            }
            _ => wire,
        }
    }

    /// `value` of type `ty` as it goes into `param_value`.
    fn encode(&self, ty: ParamType, value: f32) -> f32 {
        match (self.encoding, ty) {
            (ParamEncoding::Bytewise, ParamType::Int8 | ParamType::Int16 | ParamType::Int32) => {
                f32::from_bits(value as i32 as u32)
            }
            _ => value,
        }
    }

    /// How many.
    pub fn len(&self) -> usize {
        self.list.len()
    }

    /// None at all?
    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    /// The parameters in index order.
    pub fn iter(&self) -> impl Iterator<Item = &Param> {
        self.list.iter()
    }

    /// The value of `name`.
    pub fn get(&self, name: &str) -> Option<f32> {
        self.list.iter().find(|p| p.name == name).map(|p| p.value)
    }

    /// The index and parameter called `name`.
    fn find(&self, name: &str) -> Option<(usize, &Param)> {
        self.list.iter().enumerate().find(|(_, p)| p.name == name)
    }

    /// Set `name` to `value` as its type stores it; returns the value now stored
    /// (the old one when `value` is not finite), None for an unknown name.
    pub fn set(&mut self, name: &str, value: f32) -> Option<f32> {
        let p = self.list.iter_mut().find(|p| p.name == name)?;
        if let Some(v) = p.ty.store(value) {
            p.value = v;
        }
        Some(p.value)
    }

    /// `param_count` on the wire.
    fn count(&self) -> u16 {
        u16::try_from(self.list.len()).unwrap_or(u16::MAX)
    }

    /// PARAM_VALUE of `p`, with `index` (None = −1).
    fn value_message(&self, p: &Param, index: Option<u16>) -> MavMessage {
        let wire = self.encode(p.ty, p.value);
        messages::param_value(p.name, wire, p.ty.mav(), self.count(), index)
    }
}

impl Autopilot {
    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Set parameter `name` as PARAM_SET would (without the PARAM_VALUE echo);
    /// returns the value now stored, None for an unknown name.
    pub fn set_param(&mut self, name: &str, value: f32) -> Option<f32> {
        let stored = self.params.set(name, value);
        self.apply_params();
        stored
    }

    /// PARAM_REQUEST_LIST: every parameter, in index order.
    pub(super) fn param_list(&self, out: &mut Vec<MavMessage>) {
        for (i, p) in self.params.iter().enumerate() {
            let index = u16::try_from(i).ok();
            out.push(self.params.value_message(p, index));
        }
    }

    /// PARAM_REQUEST_READ: by index when `param_index` ≥ 0, else by name; the
    /// answer carries the request's index (−1 by name); nothing when unknown.
    pub(super) fn param_read(
        &self,
        r: &dialect::PARAM_REQUEST_READ_DATA,
        out: &mut Vec<MavMessage>,
    ) {
        let found = match usize::try_from(r.param_index) {
            Ok(i) => self.params.list.get(i).map(|p| (p, u16::try_from(i).ok())),
            Err(_) => {
                let name = r.param_id.to_str().unwrap_or("");
                self.params.find(name).map(|(_, p)| (p, None))
            }
        };
        if let Some((p, index)) = found {
            out.push(self.params.value_message(p, index));
        }
    }

    /// PARAM_SET: the stored value echoed with index −1 (as ArduPilot's
    /// `send_parameter_value`; PX4 answers so too); nothing for an unknown name.
    /// The estimator obeys the new value from now (see `ekf2`).
    pub(super) fn param_set(&mut self, s: &dialect::PARAM_SET_DATA, out: &mut Vec<MavMessage>) {
        let name = s.param_id.to_str().unwrap_or("");
        let Some((_, p)) = self.params.find(name) else {
            return;
        };
        let value = self.params.decode(p.ty, s.param_value);
        if self.params.set(name, value).is_some()
            && let Some((_, p)) = self.params.find(name)
        {
            out.push(self.params.value_message(p, None));
        }
        self.apply_params();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_fit_sixteen_characters_and_are_unique() {
        let p = Params::arducopter_extnav(1);
        for (i, a) in p.iter().enumerate() {
            assert!(a.name.len() <= 16, "{}", a.name);
            assert!(p.iter().skip(i + 1).all(|b| b.name != a.name), "{}", a.name);
        }
    }

    #[test]
    fn integers_are_rounded_and_clamped_and_nan_is_refused() {
        let mut p = Params::arducopter_extnav(7);
        assert_eq!(p.get("SYSID_THISMAV"), Some(7.0));
        assert_eq!(p.set("EK3_SRC2_POSXY", 2.6), Some(3.0));
        assert_eq!(p.set("EK3_SRC2_POSXY", 1000.0), Some(127.0));
        assert_eq!(p.set("EK3_SRC2_POSXY", f32::NAN), Some(127.0));
        assert_eq!(p.set("VISO_POS_X", 0.25), Some(0.25));
        assert_eq!(p.set("NO_SUCH_PARAM", 1.0), None);
    }
}
