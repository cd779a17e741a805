//! The walk over a ULog file's messages: the flag bits and appended data, the check of
//! each message's header and size before it is believed, the resync (on the sync magic
//! or on chained plausible headers) past damage, and the handling of each message type
//! (formats, subscriptions, information, data) into the record sink.

use super::*;

// ---------------------------------------------------------------------------------
// The walk over messages

/// Why a message was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Reject {
    /// Bad size or content (`bad_records`).
    Bad,
    /// Unknown `msg_type` or `msg_id` (`unknown_type`).
    Unknown,
}

/// What a header at some offset looks like, for skipping and resyncing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Probe {
    /// Not a message header.
    Implausible,
    /// The stretch ends here, or fewer bytes than a header remain.
    End,
    /// A plausible header whose message runs past the stretch.
    Cut,
    /// A plausible message ending at this offset.
    Next(usize),
}

/// What undoes an applied definition or subscription.
#[derive(Debug)]
pub(super) enum Undo {
    Format {
        name: String,
        previous: Option<Vec<FieldDef>>,
    },
    Subscription {
        id: u16,
        previous: Option<Subscription>,
        was_dead: bool,
    },
}

/// How a stretch of messages ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Walk {
    /// At the stretch's end exactly.
    End,
    /// A message starting at this offset runs past the stretch's end.
    Cut(usize),
}

/// The records read so far.
#[derive(Debug, Default)]
pub(super) struct Sink {
    pub(super) counts: ImportCounts,
    /// Records per topic and instance (all records whose size was right).
    pub(super) per_topic: BTreeMap<Topic, BTreeMap<u8, u64>>,
    pub(super) imu: Vec<ImuRecord>,
    pub(super) gnss_vehicle: Vec<GpsRaw>,
    pub(super) gnss_sensor: Vec<GpsRaw>,
    pub(super) attitude: Vec<AttitudeRecord>,
    pub(super) baro: Vec<BaroRecord>,
    /// (time, nav_state, arming_state) of the primary vehicle_status.
    pub(super) status: Vec<(u64, Option<u8>, Option<u8>)>,
    pub(super) origin_local: Option<LogOrigin>,
    pub(super) origin_home: Option<LogOrigin>,
    pub(super) global: Vec<GlobalRaw>,
    pub(super) local: Vec<LocalRaw>,
    pub(super) sys_name: Option<String>,
    pub(super) ver_sw: Option<String>,
    pub(super) ver_sw_release: Option<u32>,
    pub(super) dropouts: u64,
    pub(super) dropout_ms: u64,
    pub(super) logged_strings: u64,
}

pub(super) struct Reader<'a> {
    pub(super) bytes: &'a [u8],
    pub(super) formats: HashMap<String, Vec<FieldDef>>,
    pub(super) sizes: HashMap<String, Option<usize>>,
    pub(super) subs: HashMap<u16, Subscription>,
    /// `msg_id`s whose subscription could not be used (unresolvable format, removed):
    /// their data messages are counted bad, not unknown.
    pub(super) dead_ids: HashSet<u16>,
    /// Starts of the appended-data stretches, increasing, inside the file.
    pub(super) appended: Vec<usize>,
    pub(super) sink: Sink,
}

impl<'a> Reader<'a> {
    pub(super) fn new(bytes: &'a [u8]) -> Self {
        Self {
            bytes,
            formats: HashMap::new(),
            sizes: HashMap::new(),
            subs: HashMap::new(),
            dead_ids: HashSet::new(),
            appended: Vec::new(),
            sink: Sink::default(),
        }
    }

    /// Reads the flag bits, then each stretch of messages: the log, then every
    /// appended stretch (a message cut by a stretch's end is dropped, its bytes
    /// counted skipped; a message cut by the file's end sets `truncated`).
    pub(super) fn run(&mut self) -> Result<(), ULogError> {
        let len = self.bytes.len();
        let mut pos = self.read_flag_bits()?;
        let mut ends = self.appended.clone();
        ends.push(len);
        for limit in ends {
            if let Walk::Cut(at) = self.walk(pos, limit) {
                if limit == len {
                    self.sink.counts.truncated = true;
                } else {
                    self.skip(limit.saturating_sub(at));
                }
            }
            pos = limit;
        }
        Ok(())
    }

    pub(super) fn skip(&mut self, n: usize) {
        self.sink.counts.skipped_bytes = self
            .sink
            .counts
            .skipped_bytes
            .saturating_add(u64::try_from(n).unwrap_or(u64::MAX));
    }

    /// The `B` message at offset 16, if there: refuses unknown incompatible bits and
    /// records the appended-data offsets. Returns where the next message starts.
    pub(super) fn read_flag_bits(&mut self) -> Result<usize, ULogError> {
        let start = FILE_HEADER_LEN;
        let Some((size, typ)) = self.header(start) else {
            return Ok(start);
        };
        let end = start + MSG_HEADER_LEN + size;
        let payload = self.bytes.get(start + MSG_HEADER_LEN..end);
        let Some(payload) = payload.filter(|_| typ == b'B' && size >= FLAG_BITS_LEN) else {
            // No flag bits (logs before they existed), or damaged ones: the walk
            // judges the message like any other.
            return Ok(start);
        };
        let incompat = payload.get(8..16).unwrap_or_default();
        let mut unknown = Vec::new();
        for (byte, &bits) in (0u8..).zip(incompat) {
            let known = if byte == 0 {
                INCOMPAT0_DATA_APPENDED
            } else {
                0
            };
            for bit in 0..8u8 {
                if bits & !known & (1 << bit) != 0 {
                    unknown.push(FlagBit { byte, bit });
                }
            }
        }
        if !unknown.is_empty() {
            return Err(ULogError::IncompatibleFlags { unknown });
        }
        let appended = incompat
            .first()
            .is_some_and(|b| b & INCOMPAT0_DATA_APPENDED != 0);
        if appended {
            let mut last = end;
            for i in 0..3 {
                let Some(offset) = u64_at(payload, 16 + 8 * i) else {
                    continue;
                };
                if offset == 0 {
                    continue;
                }
                match usize::try_from(offset) {
                    // Data appended beyond the end of a cut copy: nothing to read there.
                    Ok(o) if o > last && o >= self.bytes.len() => {}
                    Ok(o) if o > last => {
                        self.appended.push(o);
                        last = o;
                    }
                    _ => self.sink.counts.bad_records += 1,
                }
            }
        }
        Ok(end)
    }

    /// `(msg_size, msg_type)` at `pos`.
    pub(super) fn header(&self, pos: usize) -> Option<(usize, u8)> {
        let size = u16_at(self.bytes, pos)?;
        let typ = *self.bytes.get(pos.checked_add(2)?)?;
        Some((usize::from(size), typ))
    }

    /// Reads messages from `pos` to `limit`.
    pub(super) fn walk(&mut self, mut pos: usize, limit: usize) -> Walk {
        loop {
            if pos >= limit {
                return Walk::End;
            }
            let header = self.header(pos).filter(|_| pos + MSG_HEADER_LEN <= limit);
            let Some((size, typ)) = header else {
                return Walk::Cut(pos);
            };
            let end = pos + MSG_HEADER_LEN + size;
            if end > limit {
                if self.probe(pos, limit) == Probe::Cut {
                    return Walk::Cut(pos);
                }
                self.sink.counts.bad_records += 1;
                pos = self.resync(pos, limit);
                continue;
            }
            let payload = self
                .bytes
                .get(pos + MSG_HEADER_LEN..end)
                .unwrap_or_default();
            match self.judge(typ, payload, end, limit) {
                Ok(()) => pos = end,
                Err(reject) => {
                    match reject {
                        Reject::Bad => self.sink.counts.bad_records += 1,
                        Reject::Unknown => self.sink.counts.unknown_type += 1,
                    }
                    pos = if self.probe(end, limit) == Probe::Implausible {
                        self.resync(pos, limit)
                    } else {
                        end
                    };
                }
            }
        }
    }

    /// Applies one complete message. A message whose size is fixed or checked against
    /// its format stands on its own; a variable-size one is believed only when a
    /// plausible header follows it. A definition or a subscription may be what makes
    /// the next header plausible, so it is applied first and undone if none follows.
    pub(super) fn judge(
        &mut self,
        typ: u8,
        payload: &[u8],
        end: usize,
        limit: usize,
    ) -> Result<(), Reject> {
        match typ {
            _ if !is_known_type(typ) => Err(Reject::Unknown),
            b'D' | b'S' | b'O' | b'R' => self.handle(typ, payload),
            b'F' | b'A' => {
                let undo = if typ == b'F' {
                    self.on_format(payload)?
                } else {
                    self.on_add_logged(payload)?
                };
                if self.probe(end, limit) == Probe::Implausible {
                    self.undo(undo);
                    Err(Reject::Bad)
                } else {
                    Ok(())
                }
            }
            _ if self.probe(end, limit) == Probe::Implausible => Err(Reject::Bad),
            _ => self.handle(typ, payload),
        }
    }

    pub(super) fn undo(&mut self, undo: Undo) {
        match undo {
            Undo::Format { name, previous } => {
                match previous {
                    Some(fields) => self.formats.insert(name, fields),
                    None => self.formats.remove(&name),
                };
                self.sizes.clear();
            }
            Undo::Subscription {
                id,
                previous,
                was_dead,
            } => {
                match previous {
                    Some(sub) => self.subs.insert(id, sub),
                    None => self.subs.remove(&id),
                };
                if was_dead {
                    self.dead_ids.insert(id);
                }
            }
        }
    }

    /// The next offset after `from` where reading can resume: just past a sync magic,
    /// or at the first of [`RESYNC_CHAIN`] plausible messages in a row; `limit` when
    /// there is none. The bytes passed are counted skipped.
    pub(super) fn resync(&mut self, from: usize, limit: usize) -> usize {
        let mut q = from + 1;
        while q + MSG_HEADER_LEN <= limit {
            let to = q + SYNC_MAGIC.len();
            if to <= limit && self.bytes.get(q..to) == Some(&SYNC_MAGIC[..]) {
                self.skip(to - from);
                return to;
            }
            if self.chain_holds(q, limit, RESYNC_CHAIN) {
                self.skip(q - from);
                return q;
            }
            q += 1;
        }
        self.skip(limit.saturating_sub(from));
        limit
    }

    /// `n` plausible messages follow one another from `q` (fewer when the stretch
    /// ends first).
    pub(super) fn chain_holds(&self, mut q: usize, limit: usize, n: usize) -> bool {
        for i in 0..n {
            match self.probe(q, limit) {
                Probe::Next(next) => q = next,
                Probe::End if i > 0 => return true,
                _ => return false,
            }
        }
        true
    }

    /// Whether a message header at `q` is plausible (type known, size fitting the type,
    /// content consistent where cheap to check).
    pub(super) fn probe(&self, q: usize, limit: usize) -> Probe {
        if q >= limit || q + MSG_HEADER_LEN > limit {
            return Probe::End;
        }
        let Some((size, typ)) = self.header(q) else {
            return Probe::End;
        };
        let min = match typ {
            b'F' => 4,
            b'I' | b'P' => 3,
            b'M' | b'Q' => 4,
            b'A' => 4,
            b'D' => 2,
            b'L' => 9,
            b'C' => 11,
            b'S' => SYNC_MAGIC.len(),
            b'O' | b'R' => 2,
            b'B' if q == FILE_HEADER_LEN => FLAG_BITS_LEN,
            _ => return Probe::Implausible,
        };
        if size < min || (matches!(typ, b'O' | b'R') && size != 2) {
            return Probe::Implausible;
        }
        let start = q + MSG_HEADER_LEN;
        let end = start + size;
        let available = self.bytes.get(start..end.min(limit)).unwrap_or_default();
        let plausible = match typ {
            b'D' => u16_at(available, 0).is_none_or(|id| self.data_size_fits(id, size - 2)),
            _ if end > limit => true,
            b'F' => looks_like_format(available),
            b'I' => key_fits(available),
            // Parameters are int32_t or float.
            b'P' => key_value(available).is_ok_and(|(_, _, value)| value.len() == 4),
            b'M' => {
                available.first().is_some_and(|c| *c <= 1)
                    && key_fits(available.get(1..).unwrap_or_default())
            }
            b'Q' => key_fits(available.get(1..).unwrap_or_default()),
            b'A' => available
                .get(3..)
                .filter(|name| name.len() <= MAX_NAME_LEN)
                .and_then(|name| std::str::from_utf8(name).ok())
                .is_some_and(|name| self.formats.contains_key(name)),
            b'L' => is_log_text(available, 9),
            b'C' => is_log_text(available, 11),
            b'S' => available.starts_with(&SYNC_MAGIC),
            _ => true,
        };
        match (plausible, end > limit) {
            (false, _) => Probe::Implausible,
            (true, true) => Probe::Cut,
            (true, false) => Probe::Next(end),
        }
    }

    /// A data message of `len` bytes fits subscription `id` (any size for a dead id).
    pub(super) fn data_size_fits(&self, id: u16, len: usize) -> bool {
        match self.subs.get(&id) {
            Some(sub) => (sub.size_min..=sub.size_full).contains(&len),
            None => self.dead_ids.contains(&id),
        }
    }

    pub(super) fn handle(&mut self, typ: u8, payload: &[u8]) -> Result<(), Reject> {
        match typ {
            b'D' => self.on_data(payload),
            b'R' => {
                let id = u16_at(payload, 0).ok_or(Reject::Bad)?;
                if self.subs.remove(&id).is_some() {
                    self.dead_ids.insert(id);
                }
                Ok(())
            }
            b'I' => self.on_info(payload),
            b'M' => key_value(payload.get(1..).unwrap_or_default()).map(|_| ()),
            b'P' => key_value(payload).map(|_| ()),
            b'Q' => key_value(payload.get(1..).unwrap_or_default()).map(|_| ()),
            b'L' | b'C' => {
                self.sink.logged_strings += 1;
                Ok(())
            }
            b'S' => {
                if payload.starts_with(&SYNC_MAGIC) {
                    Ok(())
                } else {
                    Err(Reject::Bad)
                }
            }
            b'O' => {
                let ms = u16_at(payload, 0).ok_or(Reject::Bad)?;
                self.sink.dropouts += 1;
                self.sink.dropout_ms += u64::from(ms);
                Ok(())
            }
            // Flag bits anywhere but first are not a valid log.
            b'B' => Err(Reject::Bad),
            _ => Err(Reject::Unknown),
        }
    }

    pub(super) fn on_format(&mut self, payload: &[u8]) -> Result<Undo, Reject> {
        let text = std::str::from_utf8(payload).map_err(|_| Reject::Bad)?;
        let (name, fields) = parse_format(text).ok_or(Reject::Bad)?;
        let previous = self.formats.insert(name.clone(), fields);
        // A redefinition changes every size computed so far.
        self.sizes.clear();
        Ok(Undo::Format { name, previous })
    }

    pub(super) fn layout(&mut self, name: &str) -> Option<Layout> {
        let defs = self.formats.get(name)?;
        let mut fields = Vec::with_capacity(defs.len());
        let mut offset = 0usize;
        let mut size_min = 0usize;
        for def in defs {
            let (elem, field_ref) = match &def.ty {
                FieldType::Basic(b) => (b.size(), Some(*b)),
                FieldType::Nested(n) => (named_size(&self.formats, &mut self.sizes, n, 1)?, None),
            };
            let size = elem.checked_mul(def.count)?;
            fields.push((
                def.name.clone(),
                field_ref.map(|ty| FieldRef {
                    offset,
                    ty,
                    count: def.count,
                }),
            ));
            offset = offset.checked_add(size)?;
            if !def.name.starts_with("_padding") {
                size_min = offset;
            }
        }
        (offset <= usize::from(u16::MAX)).then_some(Layout {
            fields,
            size_full: offset,
            size_min,
        })
    }

    pub(super) fn on_add_logged(&mut self, payload: &[u8]) -> Result<Undo, Reject> {
        let multi_id = *payload.first().ok_or(Reject::Bad)?;
        let id = u16_at(payload, 1).ok_or(Reject::Bad)?;
        let name =
            std::str::from_utf8(payload.get(3..).unwrap_or_default()).map_err(|_| Reject::Bad)?;
        let Some(layout) = self.layout(name) else {
            self.subs.remove(&id);
            self.dead_ids.insert(id);
            return Err(Reject::Bad);
        };
        let topic = Topic::from_name(name);
        let sub = Subscription {
            topic,
            multi_id,
            size_min: layout.size_min,
            size_full: layout.size_full,
            clock: layout.get("timestamp").and_then(Clock::new),
            decoder: Decoder::build(topic, &layout),
        };
        let was_dead = self.dead_ids.remove(&id);
        let previous = self.subs.insert(id, sub);
        Ok(Undo::Subscription {
            id,
            previous,
            was_dead,
        })
    }

    pub(super) fn on_info(&mut self, payload: &[u8]) -> Result<(), Reject> {
        let (ty, key, value) = key_value(payload)?;
        let text = || {
            ty.starts_with("char[").then(|| {
                String::from_utf8_lossy(value)
                    .trim_matches(char::from(0))
                    .trim()
                    .to_owned()
            })
        };
        match key {
            "sys_name" => self.sink.sys_name = text(),
            "ver_sw" => self.sink.ver_sw = text(),
            "ver_sw_release" if ty == "uint32_t" => self.sink.ver_sw_release = u32_at(value, 0),
            _ => {}
        }
        Ok(())
    }

    pub(super) fn on_data(&mut self, payload: &[u8]) -> Result<(), Reject> {
        let id = u16_at(payload, 0).ok_or(Reject::Bad)?;
        let data = payload.get(2..).unwrap_or_default();
        let Some(sub) = self.subs.get_mut(&id) else {
            return Err(if self.dead_ids.contains(&id) {
                Reject::Bad
            } else {
                Reject::Unknown
            });
        };
        if !(sub.size_min..=sub.size_full).contains(&data.len()) {
            return Err(Reject::Bad);
        }
        self.sink.record(sub, data);
        Ok(())
    }

    pub(super) fn finish(self) -> ImportedLog {
        self.sink.finish()
    }
}

/// `key_len`, then a `"type name"` key that fits the payload: the I / P shape.
pub(super) fn key_fits(payload: &[u8]) -> bool {
    key_value(payload).is_ok()
}

/// Splits an info / parameter payload into (type, name, value bytes).
pub(super) fn key_value(payload: &[u8]) -> Result<(&str, &str, &[u8]), Reject> {
    let key_len = usize::from(*payload.first().ok_or(Reject::Bad)?);
    let key = payload.get(1..1 + key_len).ok_or(Reject::Bad)?;
    if !key.iter().all(|c| c.is_ascii_graphic() || *c == b' ') {
        return Err(Reject::Bad);
    }
    let key = std::str::from_utf8(key).map_err(|_| Reject::Bad)?;
    let (ty, name) = key.split_once(' ').ok_or(Reject::Bad)?;
    if ty.is_empty() || name.is_empty() {
        return Err(Reject::Bad);
    }
    Ok((ty, name, payload.get(1 + key_len..).unwrap_or_default()))
}

/// A message type of the format guide.
pub(super) fn is_known_type(typ: u8) -> bool {
    matches!(
        typ,
        b'B' | b'F' | b'I' | b'M' | b'P' | b'Q' | b'A' | b'R' | b'D' | b'L' | b'C' | b'S' | b'O'
    )
}

/// A logged string: its level ('0'–'7' as PX4 writes it, or 0–7), then text from
/// `text_at` on (its first [`PROBE_TEXT_LEN`] bytes UTF-8, a character cut at the end
/// allowed).
pub(super) fn is_log_text(payload: &[u8], text_at: usize) -> bool {
    let level_ok = payload
        .first()
        .is_some_and(|&l| l <= 7 || (b'0'..=b'7').contains(&l));
    let text = payload.get(text_at..).unwrap_or_default();
    let head = text.get(..PROBE_TEXT_LEN).unwrap_or(text);
    level_ok && utf8_or_cut(head)
}

/// An `F` payload's start: a topic name of at most [`MAX_NAME_LEN`] bytes, a colon,
/// then printable ASCII (the first [`PROBE_TEXT_LEN`] bytes are looked at).
pub(super) fn looks_like_format(payload: &[u8]) -> bool {
    let head = payload.get(..PROBE_TEXT_LEN).unwrap_or(payload);
    let name_ok = head
        .iter()
        .take(MAX_NAME_LEN + 1)
        .position(|&c| c == b':')
        .is_some_and(|colon| colon > 0);
    name_ok && head.iter().all(|c| c.is_ascii_graphic() || *c == b' ')
}

/// UTF-8, or invalid only because the bytes end inside a character.
pub(super) fn utf8_or_cut(bytes: &[u8]) -> bool {
    match std::str::from_utf8(bytes) {
        Ok(_) => true,
        Err(e) => e.error_len().is_none(),
    }
}
