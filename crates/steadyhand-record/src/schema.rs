//! What a recording holds: the topics, their JSON schemas and the record types the loop hands
//! to the recorder.
//!
//! Every JSON topic is described once, as data, in [`TOPICS`]; the schema written into the
//! file ([`Topic::json_schema`]) and the documentation table of [`super`] come from that
//! description, and a unit test checks that every record type serializes to exactly the
//! fields its topic declares.
//!
//! Vectors (one value per degree of freedom) are JSON arrays of numbers, so Foxglove plots
//! `/device.x_m[0]`. JSON has no NaN or infinity: a non-finite value is written as `null`
//! (which the schema, saying `number`, then rejects on purpose: such a row is broken) and
//! read back as NaN.

use serde::Serialize;
use serde::ser::{SerializeSeq, Serializer};
use steadyhand_core::Vector;

use steadyhand_transport::link::MAX_FRAME_LEN;
use steadyhand_transport::packet::MAX_DOF;

/// Topic of the device state: `t`, `x_m`, `v_m`, `x_h`, `v_h`.
pub const DEVICE: &str = "/device";
/// Topic of the VE state: `t`, `x_mr`, `v_mr`, `x_e`, `v_e`.
pub const ENVIRONMENT: &str = "/ve";
/// Topic of the forces: `t`, `f_h`, `f_e`, `f_e_recv`, `force`, `gain` (each node writes
/// those it knows).
pub const FORCES: &str = "/forces";
/// Topic of the delays in force: `t`, `tau1`, `tau2`.
pub const DELAYS: &str = "/delays";
/// Topic of the live loop's timing, one message per tick.
pub const LOOP: &str = "/loop";
/// Topic of the link, endpoint and emulator counters, written periodically.
pub const LINK: &str = "/link";
/// Topic of the device watchdog's state changes.
pub const WATCHDOG: &str = "/watchdog";
/// Topic of the recorder's own counters (records written and dropped), written at every
/// flush.
pub const RECORDER: &str = "/recorder";
/// Topic of the raw frames a node sent, as encoded bytes.
pub const PACKETS_TX: &str = "/packets/tx";
/// Topic of the raw frames a node received, as the bytes that arrived.
pub const PACKETS_RX: &str = "/packets/rx";

/// Message encoding of the JSON topics.
pub const JSON_ENCODING: &str = "json";
/// Schema encoding of the JSON topics.
pub const JSON_SCHEMA_ENCODING: &str = "jsonschema";
/// Message encoding of the raw packet topics: the message data is one frame exactly as it
/// went over (or came off) the link, in the layout of [`steadyhand_transport::packet`].
pub const WIRE_ENCODING: &str = "steadyhand-wire";
/// Schema name of the raw packet topics.
pub const WIRE_SCHEMA_NAME: &str = "steadyhand.WireFrame";

/// The text stored as the schema of the raw packet topics (schema encoding
/// [`WIRE_ENCODING`]): a description of the frame layout, for a reader without steadyhand.
pub const WIRE_SCHEMA_TEXT: &str = "\
steadyhand wire frame, version 1 (little-endian)
offset size field
0      4    magic \"SHND\"
4      1    version (1)
5      1    kind: 1 Hello, 2 Bye, 3 Heartbeat, 4 DeviceState, 5 EnvironmentForce
6      1    dof (1..=6)
7      1    flags (0)
8      8    sequence number (u64)
16     8    sender monotonic timestamp, ns (u64)
24     8    echo of the peer's last timestamp, ns (u64)
32     2    payload length n (u16)
34     2    reserved (0)
36     n    payload: Hello session_id u64, rate_hz f64; Bye session_id u64; Heartbeat empty;
            DeviceState x[dof] f64, v[dof] f64, energy f64; EnvironmentForce f[dof] f64, energy f64
36+n   4    CRC-32C of bytes 0..36+n (u32)
";

/// The JSON type of a field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldKind {
    /// A number (f64).
    Number,
    /// An array of one number per degree of freedom.
    Vector,
    /// A non-negative integer (a counter).
    Integer,
    /// A string.
    Text,
}

/// One field of a topic's messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    /// JSON key.
    pub name: &'static str,
    /// JSON type.
    pub kind: FieldKind,
    /// SI unit (empty if none).
    pub unit: &'static str,
    /// Whether every message has it (otherwise only the nodes that know it write it).
    pub required: bool,
    /// What it is.
    pub description: &'static str,
}

const fn f(
    name: &'static str,
    kind: FieldKind,
    unit: &'static str,
    required: bool,
    description: &'static str,
) -> Field {
    Field { name, kind, unit, required, description }
}

use FieldKind::{Integer, Number, Text, Vector as Vec_};

/// One JSON topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic {
    /// MCAP channel topic.
    pub name: &'static str,
    /// MCAP schema name.
    pub schema_name: &'static str,
    /// What a message is.
    pub description: &'static str,
    /// The fields.
    pub fields: &'static [Field],
    /// Whether a shared recording keeps one channel per user (`/users/{i}{name}`, see
    /// [`crate::shared`]) instead of one for the node.
    pub per_user: bool,
}

const T_SIM: Field = f("t", Number, "s", true, "time of the step: simulation or device time");
const T_NODE: Field = f("t", Number, "s", true, "node time (monotonic, from the node's start)");

/// Every JSON topic, in the order channels are created.
pub const TOPICS: [Topic; 8] = [
    Topic {
        name: DEVICE,
        schema_name: "steadyhand.DeviceState",
        description: "device state of one step",
        fields: &[
            T_SIM,
            f("x_m", Vec_, "m", true, "device position"),
            f("v_m", Vec_, "m/s", true, "device velocity"),
            f("x_h", Vec_, "m", true, "position sent to the VE (x_h = x_m + x_c for MMSP)"),
            f("v_h", Vec_, "m/s", true, "its velocity"),
        ],
        per_user: true,
    },
    Topic {
        name: ENVIRONMENT,
        schema_name: "steadyhand.EnvironmentState",
        description: "VE state of one step",
        fields: &[
            T_SIM,
            f("x_mr", Vec_, "m", true, "reference fed to the VE (x_h(t - tau1) - x_s)"),
            f("v_mr", Vec_, "m/s", true, "its velocity"),
            f("x_e", Vec_, "m", true, "probe position"),
            f("v_e", Vec_, "m/s", true, "probe velocity"),
        ],
        per_user: true,
    },
    Topic {
        name: FORCES,
        schema_name: "steadyhand.Forces",
        description: "forces of one step (each node writes those it knows)",
        fields: &[
            T_SIM,
            f("f_h", Vec_, "N", false, "operator force F_h"),
            f("f_e", Vec_, "N", false, "VE force F_e computed at the VE"),
            f("f_e_recv", Vec_, "N", false, "feedback rendered at the device, alpha F_e(t - tau2)"),
            f("force", Vec_, "N", false, "force commanded on the device (after the limiter)"),
            f("gain", Number, "", false, "watchdog gain on the feedback"),
        ],
        per_user: true,
    },
    Topic {
        name: DELAYS,
        schema_name: "steadyhand.Delays",
        description: "delays in force for the samples sent at this step",
        fields: &[
            T_SIM,
            f("tau1", Number, "s", false, "device -> VE delay"),
            f("tau2", Number, "s", false, "VE -> device delay"),
        ],
        per_user: true,
    },
    Topic {
        name: LOOP,
        schema_name: "steadyhand.LoopTiming",
        description: "timing of one tick of a live paced loop",
        fields: &[
            T_NODE,
            f("tick", Integer, "", true, "tick number"),
            f("period_us", Number, "us", true, "time since the previous tick started"),
            f("period_error_us", Number, "us", true, "|period - nominal period|"),
            f("compute_us", Number, "us", true, "time the tick's work took"),
        ],
        per_user: false,
    },
    Topic {
        name: LINK,
        schema_name: "steadyhand.LinkStats",
        description: "link, endpoint and emulator counters since the node started",
        fields: &[
            T_NODE,
            f("packets_sent", Integer, "", true, "packets encoded and handed to the link"),
            f("frames_received", Integer, "", true, "frames received (decodable or not)"),
            f("state_accepted", Integer, "", true, "state packets used (newest wins)"),
            f("stale", Integer, "", true, "state packets older than one already used"),
            f("duplicate", Integer, "", true, "state packets repeating the last one used"),
            f("decode_errors", Integer, "", true, "frames that failed to decode"),
            f("foreign_dropped", Integer, "", true, "datagrams from an address not the peer's"),
            f("emulated_lost", Integer, "", true, "outgoing frames the emulator lost"),
            f("emulated_reordered", Integer, "", true, "outgoing frames delivered out of order"),
            f("emulator_held", Integer, "", true, "outgoing frames held by the emulator now"),
            f("authenticated", Integer, "", true, "1 when datagrams are sealed (Noise IK), else 0"),
            f("handshakes", Integer, "", true, "secure handshakes completed"),
            f("dropped_unauthenticated", Integer, "", true, "datagrams that did not authenticate"),
            f("dropped_replayed", Integer, "", true, "datagrams (or handshakes) replayed"),
            f("peers_refused", Integer, "", true, "handshakes refused: peer key not authorised"),
            f("peers_unreadable", Integer, "", true, "handshakes unreadable: another key or psk"),
            f("rtt_p50_ms", Number, "ms", false, "median round trip device -> VE -> device"),
            f("rtt_p99_ms", Number, "ms", false, "99th percentile round trip"),
        ],
        per_user: true,
    },
    Topic {
        name: WATCHDOG,
        schema_name: "steadyhand.WatchdogEvent",
        description: "a state change of the device's link watchdog",
        fields: &[
            T_NODE,
            f("from", Text, "", true, "state before: waiting | connected | lost"),
            f("to", Text, "", true, "state after"),
            f(
                "state",
                Integer,
                "",
                true,
                "state after as a number: 0 waiting, 1 connected, 2 lost",
            ),
            f("gain", Number, "", true, "watchdog gain at the change"),
        ],
        per_user: true,
    },
    Topic {
        name: RECORDER,
        schema_name: "steadyhand.RecorderStats",
        description: "the recorder's counters, written at every flush",
        fields: &[
            f("t", Number, "s", true, "log time of the newest record written, in seconds"),
            f("written", Integer, "", true, "records written so far"),
            f("dropped", Integer, "", true, "records dropped so far because the queue was full"),
            f("queue_capacity", Integer, "", true, "capacity of the recorder's queue"),
        ],
        per_user: false,
    },
];

/// The topic named `name`, if it is one of [`TOPICS`].
pub fn topic(name: &str) -> Option<&'static Topic> {
    TOPICS.iter().find(|t| t.name == name)
}

impl Topic {
    /// The topic's JSON schema (draft 2020-12, `"type": "object"`, no `$ref`) for vectors of
    /// `dof` entries.
    pub fn json_schema(&self, dof: usize) -> serde_json::Value {
        use serde_json::{Map, Value, json};
        let mut properties = Map::new();
        for field in self.fields {
            let mut description = field.description.to_owned();
            if !field.unit.is_empty() {
                description.push_str(&format!(" ({})", field.unit));
            }
            let schema = match field.kind {
                FieldKind::Number => json!({"type": "number", "description": description}),
                FieldKind::Integer => {
                    json!({"type": "integer", "minimum": 0, "description": description})
                }
                FieldKind::Text => json!({"type": "string", "description": description}),
                FieldKind::Vector => json!({
                    "type": "array",
                    "items": {"type": "number"},
                    "minItems": dof,
                    "maxItems": dof,
                    "description": format!("{description}, one entry per degree of freedom"),
                }),
            };
            properties.insert(field.name.to_owned(), schema);
        }
        let required: Vec<Value> = self
            .fields
            .iter()
            .filter(|f| f.required)
            .map(|f| Value::String(f.name.to_owned()))
            .collect();
        json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": self.schema_name,
            "description": self.description,
            "type": "object",
            "properties": properties,
            "required": required,
            "additionalProperties": false,
        })
    }
}

/// A vector of one value per degree of freedom (at most [`MAX_DOF`]), stored inline so that a
/// record can be queued without allocating. Serializes as a JSON array of its values.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DofVec {
    len: u8,
    values: [f64; MAX_DOF],
}

impl DofVec {
    /// The first [`MAX_DOF`] entries of `values`.
    pub fn new(values: &[f64]) -> Self {
        let len = values.len().min(MAX_DOF);
        let mut out = Self { len: len as u8, values: [0.0; MAX_DOF] };
        out.values[..len].copy_from_slice(&values[..len]);
        out
    }

    /// The values.
    pub fn as_slice(&self) -> &[f64] {
        &self.values[..usize::from(self.len)]
    }
}

impl<const N: usize> From<&Vector<N>> for DofVec {
    fn from(v: &Vector<N>) -> Self {
        Self::new(v.as_slice())
    }
}

impl<const N: usize> From<Vector<N>> for DofVec {
    fn from(v: Vector<N>) -> Self {
        Self::new(v.as_slice())
    }
}

impl Serialize for DofVec {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(usize::from(self.len)))?;
        for v in self.as_slice() {
            seq.serialize_element(v)?;
        }
        seq.end()
    }
}

/// The device state of one step ([`DEVICE`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DeviceRecord {
    /// Step time (s).
    pub t: f64,
    /// x_m (m).
    pub x_m: DofVec,
    /// ẋ_m (m/s).
    pub v_m: DofVec,
    /// x_h sent (m).
    pub x_h: DofVec,
    /// ẋ_h sent (m/s).
    pub v_h: DofVec,
}

/// The VE state of one step ([`ENVIRONMENT`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EnvironmentRecord {
    /// Step time (s).
    pub t: f64,
    /// x_mr (m).
    pub x_mr: DofVec,
    /// ẋ_mr (m/s).
    pub v_mr: DofVec,
    /// x_e (m).
    pub x_e: DofVec,
    /// ẋ_e (m/s).
    pub v_e: DofVec,
}

/// The forces of one step ([`FORCES`]); a node leaves out what it does not know.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ForceRecord {
    /// Step time (s).
    pub t: f64,
    /// F_h (N).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub f_h: Option<DofVec>,
    /// F_e at the VE (N).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub f_e: Option<DofVec>,
    /// Feedback rendered at the device, α F_e(t − τ2) (N).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub f_e_recv: Option<DofVec>,
    /// Force commanded on the device (N).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub force: Option<DofVec>,
    /// Watchdog gain.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gain: Option<f64>,
}

/// The delays in force at one step ([`DELAYS`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct DelayRecord {
    /// Step time (s).
    pub t: f64,
    /// τ1 (s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tau1: Option<f64>,
    /// τ2 (s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tau2: Option<f64>,
}

/// Timing of one live tick ([`LOOP`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopRecord {
    /// Node time (s).
    pub t: f64,
    /// Tick number.
    pub tick: u64,
    /// Time since the previous tick started (µs).
    pub period_us: f64,
    /// |period − nominal| (µs).
    pub period_error_us: f64,
    /// Time the tick's work took (µs).
    pub compute_us: f64,
}

/// Link, endpoint and emulator counters ([`LINK`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct LinkRecord {
    /// Node time (s).
    pub t: f64,
    /// Packets handed to the link.
    pub packets_sent: u64,
    /// Frames received.
    pub frames_received: u64,
    /// State packets used.
    pub state_accepted: u64,
    /// Stale state packets dropped.
    pub stale: u64,
    /// Duplicate state packets dropped.
    pub duplicate: u64,
    /// Frames that failed to decode.
    pub decode_errors: u64,
    /// Datagrams from a foreign address: the link's `dropped_foreign` (the transport's
    /// `LinkStats`), under the name format 1 recorded it with.
    pub foreign_dropped: u64,
    /// Outgoing frames the emulator lost.
    pub emulated_lost: u64,
    /// Outgoing frames delivered out of order.
    pub emulated_reordered: u64,
    /// Outgoing frames held by the emulator now.
    pub emulator_held: u64,
    /// 1 when the datagrams are sealed and authenticated, else 0.
    pub authenticated: u64,
    /// Secure handshakes completed.
    pub handshakes: u64,
    /// Datagrams that did not authenticate.
    pub dropped_unauthenticated: u64,
    /// Datagrams, or first handshake messages, replayed.
    pub dropped_replayed: u64,
    /// Handshakes refused: the peer's key is not authorised.
    pub peers_refused: u64,
    /// Handshakes that could not be read: the peer holds another key for us or another
    /// pre-shared key.
    pub peers_unreadable: u64,
    /// Median round trip (ms), device only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rtt_p50_ms: Option<f64>,
    /// 99th percentile round trip (ms), device only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rtt_p99_ms: Option<f64>,
}

/// A watchdog state change ([`WATCHDOG`]). States are `waiting`, `connected`, `lost`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WatchdogRecord {
    /// Node time (s).
    pub t: f64,
    /// State before.
    pub from: &'static str,
    /// State after.
    pub to: &'static str,
    /// State after as a number: 0 waiting, 1 connected, 2 lost.
    pub state: u8,
    /// Watchdog gain at the change.
    pub gain: f64,
}

/// The recorder's counters ([`RECORDER`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RecorderRecord {
    /// Log time of the newest record written (s).
    pub t: f64,
    /// Records written so far.
    pub written: u64,
    /// Records dropped so far.
    pub dropped: u64,
    /// Queue capacity.
    pub queue_capacity: u64,
}

/// One raw frame ([`PACKETS_TX`] / [`PACKETS_RX`]), stored inline.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct FrameRecord {
    len: u16,
    bytes: [u8; MAX_FRAME_LEN],
}

impl std::fmt::Debug for FrameRecord {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameRecord").field("bytes", &self.as_bytes()).finish()
    }
}

impl FrameRecord {
    /// The first [`MAX_FRAME_LEN`] bytes of `frame` (links never carry more).
    pub fn new(frame: &[u8]) -> Self {
        let len = frame.len().min(MAX_FRAME_LEN);
        let mut out = Self { len: len as u16, bytes: [0; MAX_FRAME_LEN] };
        out.bytes[..len].copy_from_slice(&frame[..len]);
        out
    }

    /// The frame.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }
}

/// Anything the loop hands to the recorder. Every variant is plain data of fixed size, so
/// queueing one never allocates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Record {
    /// [`DEVICE`].
    Device(DeviceRecord),
    /// [`ENVIRONMENT`].
    Environment(EnvironmentRecord),
    /// [`FORCES`].
    Forces(ForceRecord),
    /// [`DELAYS`].
    Delays(DelayRecord),
    /// [`LOOP`].
    Loop(LoopRecord),
    /// [`LINK`].
    Link(LinkRecord),
    /// [`WATCHDOG`].
    Watchdog(WatchdogRecord),
    /// [`PACKETS_TX`].
    PacketSent(FrameRecord),
    /// [`PACKETS_RX`].
    PacketReceived(FrameRecord),
}

impl Record {
    /// The topic the record goes to.
    pub fn topic(&self) -> &'static str {
        match self {
            Record::Device(_) => DEVICE,
            Record::Environment(_) => ENVIRONMENT,
            Record::Forces(_) => FORCES,
            Record::Delays(_) => DELAYS,
            Record::Loop(_) => LOOP,
            Record::Link(_) => LINK,
            Record::Watchdog(_) => WATCHDOG,
            Record::PacketSent(_) => PACKETS_TX,
            Record::PacketReceived(_) => PACKETS_RX,
        }
    }

    /// Appends the message bytes (JSON, or the raw frame) to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
        match self {
            Record::Device(r) => serde_json::to_writer(out, r),
            Record::Environment(r) => serde_json::to_writer(out, r),
            Record::Forces(r) => serde_json::to_writer(out, r),
            Record::Delays(r) => serde_json::to_writer(out, r),
            Record::Loop(r) => serde_json::to_writer(out, r),
            Record::Link(r) => serde_json::to_writer(out, r),
            Record::Watchdog(r) => serde_json::to_writer(out, r),
            Record::PacketSent(r) | Record::PacketReceived(r) => {
                out.extend_from_slice(r.as_bytes());
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(n: usize) -> DofVec {
        DofVec::new(&vec![0.5; n])
    }

    /// One record of each JSON kind, with every optional field present.
    fn full_records(n: usize) -> Vec<Record> {
        vec![
            Record::Device(DeviceRecord { t: 1.0, x_m: v(n), v_m: v(n), x_h: v(n), v_h: v(n) }),
            Record::Environment(EnvironmentRecord {
                t: 1.0,
                x_mr: v(n),
                v_mr: v(n),
                x_e: v(n),
                v_e: v(n),
            }),
            Record::Forces(ForceRecord {
                t: 1.0,
                f_h: Some(v(n)),
                f_e: Some(v(n)),
                f_e_recv: Some(v(n)),
                force: Some(v(n)),
                gain: Some(1.0),
            }),
            Record::Delays(DelayRecord { t: 1.0, tau1: Some(0.1), tau2: Some(0.2) }),
            Record::Loop(LoopRecord {
                t: 1.0,
                tick: 3,
                period_us: 1000.0,
                period_error_us: 1.0,
                compute_us: 2.0,
            }),
            Record::Link(LinkRecord {
                rtt_p50_ms: Some(1.0),
                rtt_p99_ms: Some(2.0),
                ..Default::default()
            }),
            Record::Watchdog(WatchdogRecord {
                t: 1.0,
                from: "waiting",
                to: "connected",
                state: 1,
                gain: 0.0,
            }),
        ]
    }

    #[test]
    fn every_record_serializes_to_exactly_its_topics_fields() {
        for n in [1, 3] {
            let mut records = full_records(n);
            records.push(Record::Forces(ForceRecord { t: 2.0, ..Default::default() }));
            for r in records {
                let mut bytes = Vec::new();
                r.encode(&mut bytes).unwrap();
                let value: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
                let obj = value.as_object().unwrap();
                let topic = topic(r.topic()).unwrap();
                for key in obj.keys() {
                    let field = topic.fields.iter().find(|f| f.name == key);
                    let field = field.unwrap_or_else(|| panic!("{key} not in {}", topic.name));
                    let ok = match field.kind {
                        FieldKind::Number => obj[key].is_f64(),
                        FieldKind::Integer => obj[key].is_u64(),
                        FieldKind::Text => obj[key].is_string(),
                        FieldKind::Vector => obj[key].as_array().is_some_and(|a| a.len() == n),
                    };
                    assert!(ok, "{}.{key} = {} is not a {:?}", topic.name, obj[key], field.kind);
                }
                for field in topic.fields.iter().filter(|f| f.required) {
                    assert!(obj.contains_key(field.name), "{} lacks {}", topic.name, field.name);
                }
            }
        }
    }

    #[test]
    fn full_records_cover_every_field_of_their_topic() {
        for r in full_records(2) {
            let mut bytes = Vec::new();
            r.encode(&mut bytes).unwrap();
            let value: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
            let topic = topic(r.topic()).unwrap();
            for field in topic.fields {
                assert!(value.get(field.name).is_some(), "{} lacks {}", topic.name, field.name);
            }
        }
    }

    #[test]
    fn schemas_are_flat_objects_without_refs() {
        for t in TOPICS {
            let s = t.json_schema(2);
            assert_eq!(s["type"], "object");
            assert!(!s.to_string().contains("$ref"));
            assert_eq!(s["properties"].as_object().unwrap().len(), t.fields.len());
        }
    }

    #[test]
    fn dof_vectors_keep_at_most_max_dof_values() {
        assert_eq!(DofVec::new(&[1.0, 2.0]).as_slice(), &[1.0, 2.0]);
        assert_eq!(DofVec::new(&[0.0; 9]).as_slice().len(), MAX_DOF);
        assert_eq!(FrameRecord::new(&[7u8; 300]).as_bytes().len(), MAX_FRAME_LEN);
    }
}
