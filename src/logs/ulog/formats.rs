//! The `F` format definitions of a ULog file parsed into field types, and their
//! resolved layouts (field offsets, sizes, nested types), with the bounds-checked
//! little-endian reads of a field out of a message's bytes.

use super::*;

// ---------------------------------------------------------------------------------
// Formats and layouts

/// The C basic types of the format guide.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Basic {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
    Bool,
    Char,
}

impl Basic {
    pub(super) fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "int8_t" => Self::I8,
            "uint8_t" => Self::U8,
            "int16_t" => Self::I16,
            "uint16_t" => Self::U16,
            "int32_t" => Self::I32,
            "uint32_t" => Self::U32,
            "int64_t" => Self::I64,
            "uint64_t" => Self::U64,
            "float" => Self::F32,
            "double" => Self::F64,
            "bool" => Self::Bool,
            "char" => Self::Char,
            _ => return None,
        })
    }

    pub(super) fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 | Self::Bool | Self::Char => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::I64 | Self::U64 | Self::F64 => 8,
        }
    }
}

/// A field's type as an `F` message names it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) enum FieldType {
    Basic(Basic),
    Nested(String),
}

/// One field of an `F` definition.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct FieldDef {
    pub(super) ty: FieldType,
    /// Array length (1 for a scalar).
    pub(super) count: usize,
    pub(super) name: String,
}

/// Parses `name:type field;type[n] field;…`.
pub(super) fn parse_format(text: &str) -> Option<(String, Vec<FieldDef>)> {
    let (name, rest) = text.split_once(':')?;
    if name.is_empty() || name.contains(char::is_whitespace) {
        return None;
    }
    let mut fields = Vec::new();
    for item in rest.split(';').filter(|s| !s.is_empty()) {
        fields.push(parse_field(item)?);
    }
    if fields.is_empty() {
        return None;
    }
    Some((name.to_owned(), fields))
}

/// Parses `type name` or `type[n] name`.
pub(super) fn parse_field(item: &str) -> Option<FieldDef> {
    let (ty, name) = item.split_once(' ')?;
    let name = name.trim();
    if name.is_empty() || name.contains(char::is_whitespace) {
        return None;
    }
    let (ty, count) = match ty.split_once('[') {
        Some((base, n)) => (base, n.strip_suffix(']')?.parse::<usize>().ok()?),
        None => (ty, 1),
    };
    if ty.is_empty() || count == 0 || count > usize::from(u16::MAX) {
        return None;
    }
    let ty = match Basic::parse(ty) {
        Some(b) => FieldType::Basic(b),
        None => FieldType::Nested(ty.to_owned()),
    };
    Some(FieldDef {
        ty,
        count,
        name: name.to_owned(),
    })
}

/// Where a basic-typed top-level field lies in a topic's bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct FieldRef {
    pub(super) offset: usize,
    pub(super) ty: Basic,
    pub(super) count: usize,
}

/// A topic's top-level fields with their offsets (nested fields have none: no channel
/// reads inside a nested type, but their size places the fields after them).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Layout {
    pub(super) fields: Vec<(String, Option<FieldRef>)>,
    /// Bytes with every field, trailing padding included.
    pub(super) size_full: usize,
    /// Bytes without the trailing `_padding` fields (what PX4 writes).
    pub(super) size_min: usize,
}

impl Layout {
    pub(super) fn get(&self, name: &str) -> Option<FieldRef> {
        self.fields
            .iter()
            .find(|(n, _)| n == name)
            .and_then(|(_, f)| *f)
    }

    /// A field holding at least `count` elements.
    pub(super) fn get_n(&self, name: &str, count: usize) -> Option<FieldRef> {
        self.get(name).filter(|f| f.count >= count)
    }
}

/// The byte size of a named (nested) format, memoised; `None` when it is undefined,
/// circular, deeper than [`MAX_NESTING`] or larger than a message can be.
pub(super) fn named_size(
    formats: &HashMap<String, Vec<FieldDef>>,
    sizes: &mut HashMap<String, Option<usize>>,
    name: &str,
    depth: u32,
) -> Option<usize> {
    if let Some(size) = sizes.get(name) {
        return *size;
    }
    if depth > MAX_NESTING {
        return None;
    }
    let mut total = 0usize;
    let mut ok = true;
    for field in formats.get(name)? {
        let elem = match &field.ty {
            FieldType::Basic(b) => Some(b.size()),
            FieldType::Nested(n) => named_size(formats, sizes, n, depth + 1),
        };
        match elem
            .and_then(|e| e.checked_mul(field.count))
            .and_then(|s| total.checked_add(s))
        {
            Some(t) if t <= usize::from(u16::MAX) => total = t,
            _ => {
                ok = false;
                break;
            }
        }
    }
    let size = ok.then_some(total);
    sizes.insert(name.to_owned(), size);
    size
}

// ---------------------------------------------------------------------------------
// Little-endian field access (every read bounds-checked)

pub(super) fn bytes_at<const N: usize>(data: &[u8], at: usize) -> Option<[u8; N]> {
    let end = at.checked_add(N)?;
    data.get(at..end)?.try_into().ok()
}

pub(super) fn u16_at(data: &[u8], at: usize) -> Option<u16> {
    bytes_at::<2>(data, at).map(u16::from_le_bytes)
}

pub(super) fn u32_at(data: &[u8], at: usize) -> Option<u32> {
    bytes_at::<4>(data, at).map(u32::from_le_bytes)
}

pub(super) fn u64_at(data: &[u8], at: usize) -> Option<u64> {
    bytes_at::<8>(data, at).map(u64::from_le_bytes)
}

/// Element `i` of `f` as a number (any basic type but char).
pub(super) fn num(data: &[u8], f: FieldRef, i: usize) -> Option<f64> {
    if i >= f.count {
        return None;
    }
    let at = f.offset.checked_add(i.checked_mul(f.ty.size())?)?;
    Some(match f.ty {
        Basic::F32 => f64::from(f32::from_le_bytes(bytes_at(data, at)?)),
        Basic::F64 => f64::from_le_bytes(bytes_at(data, at)?),
        // Integers: through i64 / u64; the precision lost above 2^53 does not matter
        // for the fields read as numbers (fix types, counts, scaled positions).
        _ => int(data, f, i)? as f64,
    })
}

/// Element `i` of an integer or bool field.
pub(super) fn int(data: &[u8], f: FieldRef, i: usize) -> Option<i64> {
    if i >= f.count {
        return None;
    }
    let at = f.offset.checked_add(i.checked_mul(f.ty.size())?)?;
    Some(match f.ty {
        Basic::I8 => i64::from(i8::from_le_bytes(bytes_at(data, at)?)),
        Basic::U8 | Basic::Bool | Basic::Char => i64::from(u8::from_le_bytes(bytes_at(data, at)?)),
        Basic::I16 => i64::from(i16::from_le_bytes(bytes_at(data, at)?)),
        Basic::U16 => i64::from(u16::from_le_bytes(bytes_at(data, at)?)),
        Basic::I32 => i64::from(i32::from_le_bytes(bytes_at(data, at)?)),
        Basic::U32 => i64::from(u32::from_le_bytes(bytes_at(data, at)?)),
        Basic::I64 => i64::from_le_bytes(bytes_at(data, at)?),
        Basic::U64 => i64::try_from(u64::from_le_bytes(bytes_at(data, at)?)).ok()?,
        Basic::F32 | Basic::F64 => return None,
    })
}
