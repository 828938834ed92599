//! Reading recordings back: [`Recording`], with every JSON topic as a table of numeric
//! columns, the raw frames, the metadata, and the simulated [`Trace`] when the file holds one.
//!
//! The reader scans the file from the start (it needs no summary or index), so a file cut
//! short by a crash reads up to its last complete record; [`Recording::complete`] says
//! whether the file was finished, and [`Recording::stopped_at`] why reading ended early.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use std::io::Read;

use mcap::read::{LinearReader, Options};
use mcap::records::Record as McapRecord;
use serde_json::Value;
use steadyhand_core::{Scenario, Trace};

use super::RecordError;
use super::schema;
use super::writer::{RECORDER_METADATA, SESSION_METADATA};

/// One channel of the file and what was read of it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// Channel id.
    pub id: u16,
    /// Topic.
    pub topic: String,
    /// Message encoding (`json`, `steadyhand-wire`, …).
    pub message_encoding: String,
    /// Schema name (empty without a schema).
    pub schema_name: String,
    /// Schema encoding (`jsonschema`, …).
    pub schema_encoding: String,
    /// The schema's bytes.
    pub schema: Vec<u8>,
    /// Channel metadata.
    pub metadata: BTreeMap<String, String>,
    /// Messages read.
    pub messages: u64,
    /// Messages whose JSON could not be parsed (skipped).
    pub bad_messages: u64,
    /// Smallest log time (ns).
    pub first_log_time: Option<u64>,
    /// Largest log time (ns).
    pub last_log_time: Option<u64>,
}

/// The messages of one JSON topic as numeric columns, one row per message in file order.
///
/// A number field `name` becomes column `name`; an array becomes `name_0`, `name_1`, …; a
/// nested object `a.b`; `true`/`false` become 1/0; `null` and fields a message lacks are NaN;
/// strings are left out.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    /// Log time of each row (ns).
    pub log_time: Vec<u64>,
    names: Vec<String>,
    columns: Vec<Vec<f64>>,
    index: HashMap<String, usize>,
}

impl Table {
    /// Rows.
    pub fn len(&self) -> usize {
        self.log_time.len()
    }

    /// Whether the table has no rows.
    pub fn is_empty(&self) -> bool {
        self.log_time.is_empty()
    }

    /// Column names, in the order they first appeared.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// A column by name.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.index.get(name).map(|&i| self.columns[i].as_slice())
    }

    fn cell(&mut self, name: &str, value: f64) {
        let i = match self.index.get(name) {
            Some(&i) => i,
            None => {
                let i = self.columns.len();
                self.names.push(name.to_owned());
                self.index.insert(name.to_owned(), i);
                // Rows before this one did not have the field.
                self.columns.push(vec![f64::NAN; self.log_time.len() - 1]);
                i
            }
        };
        let col = &mut self.columns[i];
        if col.len() < self.log_time.len() {
            col.push(value);
        }
    }

    fn flatten(&mut self, name: &mut String, value: &Value) {
        match value {
            Value::Number(n) => self.cell(name, n.as_f64().unwrap_or(f64::NAN)),
            Value::Null => self.cell(name, f64::NAN),
            Value::Bool(b) => self.cell(name, if *b { 1.0 } else { 0.0 }),
            Value::String(_) => {}
            Value::Array(items) => {
                let len = name.len();
                for (i, item) in items.iter().enumerate() {
                    name.truncate(len);
                    name.push('_');
                    name.push_str(&i.to_string());
                    self.flatten(name, item);
                }
                name.truncate(len);
            }
            Value::Object(map) => {
                let len = name.len();
                for (k, v) in map {
                    name.truncate(len);
                    if len > 0 {
                        name.push('.');
                    }
                    name.push_str(k);
                    self.flatten(name, v);
                }
                name.truncate(len);
            }
        }
    }

    fn push(&mut self, log_time: u64, value: &Value) {
        self.log_time.push(log_time);
        let mut name = String::with_capacity(32);
        self.flatten(&mut name, value);
        let rows = self.log_time.len();
        for col in &mut self.columns {
            if col.len() < rows {
                col.push(f64::NAN);
            }
        }
    }
}

/// The raw frames of one packet topic, in file order.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Frames {
    /// Log time of each frame (ns).
    pub log_time: Vec<u64>,
    ends: Vec<usize>,
    bytes: Vec<u8>,
}

impl Frames {
    /// Frames.
    pub fn len(&self) -> usize {
        self.log_time.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.log_time.is_empty()
    }

    /// Frame `i`.
    pub fn get(&self, i: usize) -> Option<&[u8]> {
        let end = *self.ends.get(i)?;
        let start = if i == 0 { 0 } else { self.ends[i - 1] };
        Some(&self.bytes[start..end])
    }

    /// Every frame with its log time.
    pub fn iter(&self) -> impl Iterator<Item = (u64, &[u8])> + '_ {
        (0..self.len()).filter_map(|i| Some((self.log_time[i], self.get(i)?)))
    }

    fn push(&mut self, log_time: u64, data: &[u8]) {
        self.log_time.push(log_time);
        self.bytes.extend_from_slice(data);
        self.ends.push(self.bytes.len());
    }
}

/// A recording read back. See the module docs.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Whether the file was finished (it has its data-end record): false after a crash.
    pub complete: bool,
    /// Why reading stopped before the end of the file, if it did.
    pub stopped_at: Option<String>,
    /// Metadata records by name (the last one of each name wins).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Channels, by id.
    pub channels: BTreeMap<u16, ChannelInfo>,
    /// JSON topics as tables, by topic.
    pub tables: BTreeMap<String, Table>,
    /// Raw packet topics, by topic.
    pub frames: BTreeMap<String, Frames>,
}

struct Schema {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

impl Recording {
    /// Reads the file at `path`.
    pub fn read(path: impl AsRef<Path>) -> Result<Self, RecordError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path)
            .map_err(|source| RecordError::Io { path: path.to_owned(), source })?;
        Self::from_bytes(&bytes)
    }

    /// Reads a recording from memory. Fails only if the bytes are not an MCAP file at all
    /// (no valid header); damage later on ends reading early (see [`Recording::stopped_at`]).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, RecordError> {
        if bytes.len() < 8 || &bytes[..8] != b"\x89MCAP0\r\n" {
            return Err(RecordError::Format("not an MCAP file (bad magic)".into()));
        }
        let mut reader =
            Reader { out: Recording::default(), schemas: HashMap::new(), header: false };
        let linear = LinearReader::new_with_options(bytes, Options::IgnoreEndMagic.into())?;
        for record in linear {
            let record = match record {
                Ok(r) => r,
                Err(e) => {
                    reader.out.stopped_at = Some(e.to_string());
                    break;
                }
            };
            if let Err(e) = reader.record(record) {
                reader.out.stopped_at = Some(e.to_string());
                break;
            }
        }
        if !reader.header {
            return Err(RecordError::Format(format!(
                "not an MCAP file: {}",
                reader.out.stopped_at.unwrap_or_else(|| "no header record".into())
            )));
        }
        Ok(reader.out)
    }

    /// The session metadata (see [`super::SessionInfo`]), if the file has it.
    pub fn session(&self) -> Option<&BTreeMap<String, String>> {
        self.metadata.get(SESSION_METADATA)
    }

    /// The scenario stored in the session metadata, if any.
    pub fn scenario(&self) -> Result<Option<Scenario>, RecordError> {
        match self.session().and_then(|s| s.get("scenario")) {
            Some(text) => Scenario::from_toml_str(text)
                .map(Some)
                .map_err(|e| RecordError::Format(format!("stored scenario: {e}"))),
            None => Ok(None),
        }
    }

    /// Records the writer dropped: from the final metadata if the file was finished, else
    /// from the last [`schema::RECORDER`] message read (written at every flush).
    pub fn dropped(&self) -> Option<u64> {
        if let Some(d) = self.metadata.get(RECORDER_METADATA).and_then(|m| m.get("dropped")) {
            return d.parse().ok();
        }
        let t = self.tables.get(schema::RECORDER)?;
        t.column("dropped")?.last().map(|&d| d as u64)
    }

    /// The channel on `topic`.
    pub fn channel(&self, topic: &str) -> Option<&ChannelInfo> {
        self.channels.values().find(|c| c.topic == topic)
    }

    /// Messages read, all channels together.
    pub fn message_count(&self) -> u64 {
        self.channels.values().map(|c| c.messages).sum()
    }

    /// Smallest and largest log time over all messages (ns).
    pub fn time_range(&self) -> Option<(u64, u64)> {
        let first = self.channels.values().filter_map(|c| c.first_log_time).min()?;
        let last = self.channels.values().filter_map(|c| c.last_log_time).max()?;
        Some((first, last))
    }

    /// Degrees of freedom from the session metadata.
    pub fn dof(&self) -> Option<usize> {
        self.session()?.get("dof")?.parse().ok()
    }

    /// Whether the file holds a whole simulated trace (the four per-step topics with every
    /// column, row for row), so that [`Recording::trace`] succeeds.
    pub fn has_trace(&self) -> bool {
        self.trace().is_ok()
    }

    /// The simulated trace, exactly as it was written by [`super::write_trace`]: needs the
    /// session metadata (dof, dt, scenario for the walls) and one message per step on each of
    /// [`schema::DEVICE`], [`schema::ENVIRONMENT`], [`schema::FORCES`] (with `f_h`, `f_e`,
    /// `f_e_recv`) and [`schema::DELAYS`] (with `tau1`, `tau2`), at the same log times.
    pub fn trace(&self) -> Result<Trace, RecordError> {
        let bad = |reason: String| RecordError::Format(reason);
        let session = self.session().ok_or_else(|| bad("no session metadata".into()))?;
        let dof = self.dof().ok_or_else(|| bad("session metadata lacks dof".into()))?;
        if !(1..=steadyhand_transport::packet::MAX_DOF).contains(&dof) {
            return Err(bad(format!("dof {dof} out of range")));
        }
        let dt: f64 = session
            .get("dt")
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| bad("session metadata lacks dt".into()))?;
        let walls = self.scenario()?.map(|s| s.environment.walls).unwrap_or_default();
        let table = |topic: &str| {
            self.tables.get(topic).ok_or_else(|| bad(format!("no messages on {topic}")))
        };
        let groups = [
            (schema::DEVICE, &["t", "x_m", "v_m", "x_h", "v_h"][..]),
            (schema::ENVIRONMENT, &["x_mr", "v_mr", "x_e", "v_e"][..]),
            (schema::FORCES, &["f_h", "f_e", "f_e_recv"][..]),
            (schema::DELAYS, &["tau1", "tau2"][..]),
        ];
        let device = table(schema::DEVICE)?;
        let steps = device.len();
        let mut trace = Trace::with_capacity(dof, dt, walls, steps);
        for (topic, names) in groups {
            let t = table(topic)?;
            if t.log_time != device.log_time {
                return Err(bad(format!(
                    "{topic} has {} messages at other log times than {}'s {steps}",
                    t.len(),
                    schema::DEVICE
                )));
            }
            for name in names {
                let scalar = matches!(*name, "t" | "tau1" | "tau2");
                let width = if scalar { 1 } else { dof };
                let cols: Vec<&[f64]> = (0..width)
                    .map(|i| {
                        let col = if scalar { name.to_string() } else { format!("{name}_{i}") };
                        t.column(&col).ok_or_else(|| bad(format!("{topic} lacks {col}")))
                    })
                    .collect::<Result<_, _>>()?;
                if !scalar && t.column(&format!("{name}_{dof}")).is_some() {
                    return Err(bad(format!("{topic}.{name} has more than {dof} entries")));
                }
                let dest = trace_column(&mut trace, name);
                for k in 0..steps {
                    dest.extend(cols.iter().map(|c| c[k]));
                }
            }
        }
        Ok(trace)
    }
}

fn trace_column<'a>(trace: &'a mut Trace, name: &str) -> &'a mut Vec<f64> {
    match name {
        "t" => &mut trace.t,
        "x_m" => &mut trace.x_m,
        "v_m" => &mut trace.v_m,
        "x_h" => &mut trace.x_h,
        "v_h" => &mut trace.v_h,
        "x_mr" => &mut trace.x_mr,
        "v_mr" => &mut trace.v_mr,
        "x_e" => &mut trace.x_e,
        "v_e" => &mut trace.v_e,
        "f_h" => &mut trace.f_h,
        "f_e" => &mut trace.f_e,
        "f_e_recv" => &mut trace.f_e_recv,
        "tau1" => &mut trace.tau1,
        _ => &mut trace.tau2,
    }
}

/// The largest uncompressed chunk the reader accepts (steadyhand writes chunks of about
/// 1 MiB; other writers' defaults are smaller still).
pub const MAX_CHUNK_LEN: u64 = 64 << 20;

/// Decompresses a chunk's records, trusting none of its header's sizes beyond
/// [`MAX_CHUNK_LEN`]. (The `mcap` crate's chunk reader sizes its buffers from the header, which
/// a damaged file can make absurd.)
fn decompress_chunk(
    header: &mcap::records::ChunkHeader,
    data: &[u8],
) -> Result<Vec<u8>, RecordError> {
    let damaged = |why: String| RecordError::Format(format!("damaged chunk: {why}"));
    let size = header.uncompressed_size;
    if size > MAX_CHUNK_LEN {
        return Err(damaged(format!("{size} bytes uncompressed exceeds {MAX_CHUNK_LEN}")));
    }
    let mut out = Vec::new();
    let limit = size + 1;
    let read = match header.compression.as_str() {
        "" => {
            out.extend_from_slice(data);
            Ok(data.len())
        }
        "zstd" => {
            zstd::stream::read::Decoder::new(data).and_then(|d| d.take(limit).read_to_end(&mut out))
        }
        "lz4" => lz4::Decoder::new(data).and_then(|d| d.take(limit).read_to_end(&mut out)),
        other => return Err(damaged(format!("unknown compression `{other}`"))),
    };
    read.map_err(|e| damaged(e.to_string()))?;
    if out.len() as u64 != size {
        return Err(damaged(format!("{} bytes decompressed, header says {size}", out.len())));
    }
    Ok(out)
}

struct Reader {
    out: Recording,
    schemas: HashMap<u16, Schema>,
    header: bool,
}

impl Reader {
    fn record(&mut self, record: McapRecord<'_>) -> Result<(), RecordError> {
        match record {
            McapRecord::Header(_) => self.header = true,
            McapRecord::Schema { header, data } => {
                self.schemas.insert(
                    header.id,
                    Schema {
                        name: header.name,
                        encoding: header.encoding,
                        data: data.into_owned(),
                    },
                );
            }
            McapRecord::Channel(c) => {
                let schema = self.schemas.get(&c.schema_id);
                self.out.channels.entry(c.id).or_insert_with(|| ChannelInfo {
                    id: c.id,
                    topic: c.topic,
                    message_encoding: c.message_encoding,
                    schema_name: schema.map(|s| s.name.clone()).unwrap_or_default(),
                    schema_encoding: schema.map(|s| s.encoding.clone()).unwrap_or_default(),
                    schema: schema.map(|s| s.data.clone()).unwrap_or_default(),
                    metadata: c.metadata,
                    messages: 0,
                    bad_messages: 0,
                    first_log_time: None,
                    last_log_time: None,
                });
            }
            McapRecord::Message { header, data } => self.message(header, data)?,
            McapRecord::Chunk { header, data } => {
                let content = decompress_chunk(&header, &data)?;
                for inner in LinearReader::sans_magic(&content) {
                    self.record(inner?)?;
                }
            }
            McapRecord::Metadata(m) => {
                self.out.metadata.insert(m.name, m.metadata);
            }
            McapRecord::DataEnd(_) => self.out.complete = true,
            _ => {}
        }
        Ok(())
    }

    fn message(
        &mut self,
        header: mcap::records::MessageHeader,
        data: Cow<'_, [u8]>,
    ) -> Result<(), RecordError> {
        let channel = self.out.channels.get_mut(&header.channel_id).ok_or_else(|| {
            RecordError::Format(format!("message on unknown channel {}", header.channel_id))
        })?;
        let t = header.log_time;
        channel.messages += 1;
        channel.first_log_time = Some(channel.first_log_time.map_or(t, |f| f.min(t)));
        channel.last_log_time = Some(channel.last_log_time.map_or(t, |l| l.max(t)));
        match channel.message_encoding.as_str() {
            schema::JSON_ENCODING => match serde_json::from_slice::<Value>(&data) {
                Ok(value) => {
                    self.out.tables.entry(channel.topic.clone()).or_default().push(t, &value)
                }
                Err(_) => channel.bad_messages += 1,
            },
            _ => self.out.frames.entry(channel.topic.clone()).or_default().push(t, &data),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_flatten_arrays_and_fill_missing_fields_with_nan() {
        let mut t = Table::default();
        t.push(1, &serde_json::json!({"t": 0.5, "x": [1.0, 2.0], "s": "text"}));
        t.push(2, &serde_json::json!({"t": 1.5, "g": 3, "n": null, "o": {"a": true}}));
        assert_eq!(t.names(), ["t", "x_0", "x_1", "g", "n", "o.a"]);
        assert_eq!(t.column("t").unwrap(), [0.5, 1.5]);
        assert_eq!(t.column("x_1").unwrap()[0], 2.0);
        assert!(t.column("x_1").unwrap()[1].is_nan());
        assert!(t.column("g").unwrap()[0].is_nan());
        assert_eq!(t.column("g").unwrap()[1], 3.0);
        assert!(t.column("n").unwrap()[1].is_nan());
        let oa = t.column("o.a").unwrap();
        assert!(oa[0].is_nan() && oa[1] == 1.0);
    }

    #[test]
    fn garbage_is_a_typed_error() {
        assert!(Recording::from_bytes(b"").is_err());
        assert!(Recording::from_bytes(b"not an mcap file at all").is_err());
        let mut fake = b"\x89MCAP0\r\n".to_vec();
        fake.extend_from_slice(&[0xff; 64]);
        assert!(Recording::from_bytes(&fake).is_err());
    }
}
