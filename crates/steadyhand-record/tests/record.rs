//! MCAP recording: real files written by the recorder, read back by steadyhand's reader and,
//! independently, by the `mcap` crate's own message stream and summary reader.

use std::io::{Cursor, Seek, SeekFrom, Write};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use proptest::prelude::*;
use steadyhand_core::{CompensatorKind, Scenario, Trace, simulate};
use steadyhand_record::{
    self as record, Compression, DelayRecord, DeviceRecord, DofVec, McapSink, Record, RecordError,
    Recorder, RecorderConfig, Recording, SessionInfo, TapLink, schema,
};
use steadyhand_transport::{
    Body, DeviceState, InProcessLink, Link, ManualClock, Packet, decode, encode_to_vec,
};

fn temp_path(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("steadyhand-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn scenario(name: &str, duration: f64) -> Scenario {
    let mut s = Scenario::preset(name).unwrap();
    s.duration = duration;
    s
}

/// fig4 as a 3-DOF contact with a diagonal wall.
fn three_dof(duration: f64) -> Scenario {
    scenario("fig4-3dof", duration)
}

fn record_simulation(
    s: &Scenario,
    kind: CompensatorKind,
    c: Compression,
    name: &str,
) -> (Trace, std::path::PathBuf) {
    let trace = simulate(s, kind).unwrap();
    let path = temp_path(name);
    let session = SessionInfo::simulation(s, kind).unwrap();
    let stats = record::write_trace(&path, &trace, &session, c).unwrap();
    assert_eq!(stats.written, 4 * trace.len() as u64);
    assert_eq!(stats.dropped, 0);
    (trace, path)
}

#[test]
fn a_recorded_simulation_reads_back_exactly() {
    let cases = [
        (scenario("fig4", 6.0), CompensatorKind::Mmsp, Compression::Zstd),
        (scenario("fig5-both", 4.0), CompensatorKind::Mmsp, Compression::Lz4),
        (scenario("fig6", 3.0), CompensatorKind::None, Compression::None),
        (three_dof(3.0), CompensatorKind::Mmsp, Compression::Zstd),
    ];
    for (i, (s, kind, c)) in cases.iter().enumerate() {
        let (trace, path) = record_simulation(s, *kind, *c, &format!("exact-{i}.mcap"));
        let rec = Recording::read(&path).unwrap();
        assert!(rec.complete && rec.stopped_at.is_none());
        let back = rec.trace().unwrap();
        // Bit for bit, every column, and the metadata the metrics need.
        assert_eq!(back, trace, "{} / {kind} / {c:?}", s.name);
        assert_eq!(rec.dropped(), Some(0));
    }
}

#[test]
fn the_mcap_crate_reads_every_step_with_its_sim_time_and_values() {
    let s = scenario("fig5-both", 3.0);
    let (trace, path) =
        record_simulation(&s, CompensatorKind::Mmsp, Compression::Zstd, "independent.mcap");
    let bytes = std::fs::read(&path).unwrap();

    // The summary the writer put at the end of the file.
    let summary = mcap::Summary::read(&bytes).unwrap().expect("finished files have a summary");
    let stats = summary.stats.unwrap();
    let counts: std::collections::BTreeMap<String, u64> = summary
        .channels
        .values()
        .map(|c| (c.topic.clone(), stats.channel_message_counts.get(&c.id).copied().unwrap_or(0)))
        .collect();
    let steps = trace.len() as u64;
    for topic in [schema::DEVICE, schema::ENVIRONMENT, schema::FORCES, schema::DELAYS] {
        assert_eq!(counts[topic], steps, "{topic}");
    }
    for topic in [schema::LOOP, schema::LINK, schema::WATCHDOG, schema::PACKETS_TX] {
        assert_eq!(counts[topic], 0, "a simulation has no {topic}");
    }
    assert_eq!(stats.message_start_time, 0);
    assert_eq!(stats.message_end_time, ((steps - 1) as f64 * s.dt * 1e9).round() as u64);

    // Every message, decoded as plain JSON, against the trace.
    let mut k_device = 0usize;
    let mut k_delays = 0usize;
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let schema = message.channel.schema.as_ref().unwrap();
        assert_eq!(message.channel.message_encoding, "json");
        assert_eq!(schema.encoding, "jsonschema");
        let v: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
        match message.channel.topic.as_str() {
            "/device" => {
                let k = k_device;
                k_device += 1;
                assert_eq!(message.log_time, (k as f64 * 1e6).round() as u64);
                assert_eq!(v["t"].as_f64().unwrap(), trace.t[k]);
                assert_eq!(v["x_m"][0].as_f64().unwrap(), trace.x_m[k]);
                assert_eq!(v["x_h"][0].as_f64().unwrap(), trace.x_h[k]);
            }
            "/delays" => {
                let k = k_delays;
                k_delays += 1;
                assert_eq!(v["tau1"].as_f64().unwrap(), trace.tau1[k]);
                assert_eq!(v["tau2"].as_f64().unwrap(), trace.tau2[k]);
            }
            _ => {}
        }
    }
    assert_eq!((k_device, k_delays), (trace.len(), trace.len()));
}

#[test]
fn session_metadata_names_scenario_compensator_versions_and_seed() {
    let s = scenario("fig6", 1.0);
    let (_, path) = record_simulation(&s, CompensatorKind::None, Compression::Zstd, "meta.mcap");
    let rec = Recording::read(&path).unwrap();
    let session = rec.session().unwrap();
    assert_eq!(session["role"], "sim");
    assert_eq!(session["compensator"], "none");
    assert_eq!(session["scenario_name"], "fig6");
    assert_eq!(session["seed"], "none");
    assert_eq!(session["log_time"], "sim");
    assert_eq!(session["steadyhand_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(session["wire_version"], "2", "wire format 2: seats and Refused");
    assert_eq!(rec.scenario().unwrap().unwrap(), s);

    let live = SessionInfo::live("device", &s, CompensatorKind::Mmsp, 1000.0, Some(42)).unwrap();
    assert_eq!(live.to_metadata()["seed"], "42");
    assert_eq!(live.to_metadata()["log_time"], "monotonic");
}

#[test]
fn write_trace_rejects_a_trace_of_another_dof() {
    let s = scenario("fig4", 0.1);
    let trace = simulate(&three_dof(0.1), CompensatorKind::Mmsp).unwrap();
    let session = SessionInfo::simulation(&s, CompensatorKind::Mmsp).unwrap();
    let err = record::write_trace(&temp_path("dof.mcap"), &trace, &session, Compression::Zstd);
    assert!(matches!(err, Err(RecordError::Format(_))));
}

#[test]
fn a_recording_without_the_sim_topics_has_no_trace() {
    let s = scenario("fig4", 0.1);
    let session = SessionInfo::live("device", &s, CompensatorKind::Mmsp, 1000.0, None).unwrap();
    let sink = SharedSink::default();
    let mut mcap = McapSink::new(sink.clone(), &session, Compression::None).unwrap();
    mcap.write(5, &device_record(0.0)).unwrap();
    mcap.write(5, &Record::Delays(DelayRecord { t: 0.0, tau1: Some(0.5), tau2: None })).unwrap();
    mcap.finish(0, 0).unwrap();
    let rec = Recording::from_bytes(&sink.contents()).unwrap();
    assert_eq!(rec.tables[schema::DEVICE].len(), 1);
    // A device node sees neither the VE state nor τ2: no trace, and the reason says so.
    assert!(!rec.has_trace());
    assert!(matches!(rec.trace(), Err(RecordError::Format(_))));
    let delays = &rec.tables[schema::DELAYS];
    assert_eq!(delays.column("tau1").unwrap(), [0.5]);
    assert!(delays.column("tau2").is_none());
}

/// A `Write + Seek` destination shared with the test, which can stall every write.
#[derive(Clone, Default)]
struct SharedSink {
    bytes: Arc<Mutex<Cursor<Vec<u8>>>>,
    gate: Arc<(Mutex<Gate>, Condvar)>,
}

#[derive(Default)]
struct Gate {
    stalled: bool,
    waiting: usize,
}

impl SharedSink {
    fn set_stalled(&self, stalled: bool) {
        let (m, c) = &*self.gate;
        m.lock().unwrap().stalled = stalled;
        c.notify_all();
    }

    /// Waits until a writer is blocked in the gate.
    fn wait_for_blocked_writer(&self) {
        let (m, c) = &*self.gate;
        let mut g = m.lock().unwrap();
        while g.waiting == 0 {
            g = c.wait(g).unwrap();
        }
    }

    fn len(&self) -> usize {
        self.bytes.lock().unwrap().get_ref().len()
    }

    fn contents(&self) -> Vec<u8> {
        self.bytes.lock().unwrap().get_ref().clone()
    }
}

impl Write for SharedSink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let (m, c) = &*self.gate;
        let mut g = m.lock().unwrap();
        while g.stalled {
            g.waiting += 1;
            c.notify_all();
            g = c.wait(g).unwrap();
            g.waiting -= 1;
        }
        drop(g);
        self.bytes.lock().unwrap().write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Seek for SharedSink {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.bytes.lock().unwrap().seek(pos)
    }
}

fn device_record(t: f64) -> Record {
    let d = DofVec::new(&[t]);
    Record::Device(DeviceRecord { t, x_m: d, v_m: d, x_h: d, v_h: d })
}

#[test]
fn a_stalled_writer_never_blocks_the_producer_and_every_drop_is_counted() {
    let sink = SharedSink::default();
    let session =
        SessionInfo::live("device", &scenario("fig4", 1.0), CompensatorKind::Mmsp, 1e3, None)
            .unwrap();
    let mcap = McapSink::new(sink.clone(), &session, Compression::None).unwrap();
    sink.set_stalled(true);
    let capacity = 64;
    let config = RecorderConfig {
        queue_capacity: capacity,
        flush_interval: Duration::from_millis(1),
        compression: Compression::None,
    };
    let recorder = Recorder::start(mcap, config).unwrap();
    // The first record makes the writer flush, and block in the stalled file.
    assert!(recorder.try_record(0, device_record(0.0)));
    sink.wait_for_blocked_writer();

    // The "loop": many more records than the queue holds, offered from another thread so a
    // blocking call would show as a missing answer rather than a hung test.
    let offered = 10 * capacity;
    let sender = recorder.sender();
    let (done_tx, done_rx) = mpsc::channel();
    std::thread::spawn(move || {
        let accepted =
            (1..=offered).filter(|&i| sender.try_record(i as u64, device_record(i as f64))).count();
        done_tx.send(accepted).unwrap();
    });
    let accepted = done_rx
        .recv_timeout(Duration::from_secs(60))
        .expect("try_record blocked on a stalled writer");
    // The writer is stuck, so exactly the queue's capacity got in and the rest was dropped.
    assert_eq!(accepted, capacity);
    assert_eq!(recorder.dropped(), (offered - capacity) as u64);

    sink.set_stalled(false);
    let stats = recorder.finish().unwrap();
    assert_eq!(stats.written, 1 + capacity as u64);
    assert_eq!(stats.dropped, (offered - capacity) as u64);

    let rec = Recording::from_bytes(&sink.contents()).unwrap();
    assert!(rec.complete);
    assert_eq!(rec.dropped(), Some((offered - capacity) as u64));
    let device = &rec.tables[schema::DEVICE];
    assert_eq!(device.len(), 1 + capacity);
    // What was written is the first records offered, in order.
    let t: Vec<f64> = (0..=capacity).map(|i| i as f64).collect();
    assert_eq!(device.column("t").unwrap(), t.as_slice());
    // The periodic /recorder message carries the count too (what a crash would leave).
    let stats = &rec.tables[schema::RECORDER];
    assert_eq!(*stats.column("dropped").unwrap().last().unwrap(), (offered - capacity) as f64);
}

#[test]
fn records_offered_after_finish_are_dropped_not_lost_silently() {
    let path = temp_path("after-finish.mcap");
    let session =
        SessionInfo::live("ve", &scenario("fig4", 1.0), CompensatorKind::Mmsp, 1e3, None).unwrap();
    let recorder = Recorder::create(&path, &session, RecorderConfig::default()).unwrap();
    let late = recorder.sender();
    for i in 0..10 {
        assert!(recorder.try_record(i, device_record(i as f64)));
    }
    let stats = recorder.finish().unwrap();
    assert_eq!((stats.written, stats.dropped), (10, 0));
    assert!(!late.try_record(11, device_record(11.0)));
    assert_eq!(late.dropped(), 1);
    assert_eq!(Recording::read(&path).unwrap().tables[schema::DEVICE].len(), 10);
}

#[test]
fn invalid_recorder_settings_are_typed_errors() {
    let session =
        SessionInfo::live("ve", &scenario("fig4", 1.0), CompensatorKind::Mmsp, 1e3, None).unwrap();
    let path = temp_path("bad-config.mcap");
    for config in [
        RecorderConfig { queue_capacity: 0, ..Default::default() },
        RecorderConfig { flush_interval: Duration::ZERO, ..Default::default() },
    ] {
        assert!(matches!(Recorder::create(&path, &session, config), Err(RecordError::Format(_))));
    }
    let missing = std::env::temp_dir().join("no-such-dir-steadyhand").join("x.mcap");
    assert!(matches!(
        Recorder::create(&missing, &session, RecorderConfig::default()),
        Err(RecordError::Io { .. })
    ));
    assert!(matches!(Recording::read(&missing), Err(RecordError::Io { .. })));
}

fn state_packet(sequence: u64, sent_ns: u64, x: f64) -> Packet {
    let mut s = DeviceState::default();
    s.x[0] = x;
    Packet { dof: 1, sequence, sent_ns, echo_ns: 0, body: Body::DeviceState(s) }
}

#[test]
fn a_tap_records_frames_as_sent_and_received_with_the_node_time() {
    let path = temp_path("tap.mcap");
    let session =
        SessionInfo::live("device", &scenario("fig4", 1.0), CompensatorKind::Mmsp, 1e3, None)
            .unwrap();
    let recorder = Recorder::create(&path, &session, RecorderConfig::default()).unwrap();
    let clock = ManualClock::new();
    let (a, mut b) = InProcessLink::pair();
    let mut tap = TapLink::new(a, clock.clone(), recorder.sender());
    let mut sent = Vec::new();
    let mut echoed = Vec::new();
    let mut buf = [0u8; 256];
    for k in 1..=20u64 {
        clock.set(Duration::from_millis(k));
        let frame = encode_to_vec(&state_packet(k, k * 1_000_000, k as f64 * 0.01)).unwrap();
        tap.send(&frame).unwrap();
        sent.push(frame);
        // The peer answers every other frame.
        if k % 2 == 0 {
            let n = b.try_recv(&mut buf).unwrap().unwrap();
            b.send(&buf[..n]).unwrap();
            echoed.push((k, buf[..n].to_vec()));
        }
        let _ = tap.try_recv(&mut buf).unwrap();
    }
    drop(tap);
    recorder.finish().unwrap();

    let rec = Recording::read(&path).unwrap();
    let tx = &rec.frames[schema::PACKETS_TX];
    assert_eq!(tx.len(), 20);
    for (i, (t, bytes)) in tx.iter().enumerate() {
        assert_eq!(bytes, sent[i].as_slice());
        assert_eq!(t, (i as u64 + 1) * 1_000_000);
        // The frames are real packets: they decode, and carry what was sent.
        assert_eq!(decode(bytes).unwrap().sequence, i as u64 + 1);
    }
    let rx = &rec.frames[schema::PACKETS_RX];
    assert_eq!(rx.len(), echoed.len());
    for ((t, bytes), (k, expected)) in rx.iter().zip(&echoed) {
        assert_eq!(bytes, expected.as_slice());
        assert_eq!(t, k * 1_000_000);
    }
    let channel = rec.channel(schema::PACKETS_TX).unwrap();
    assert_eq!(channel.message_encoding, "steadyhand-wire");
    assert_eq!(channel.metadata["direction"], "tx");
    assert!(String::from_utf8_lossy(&channel.schema).contains("CRC-32C"));
}

/// Writes 10 flushes of 100 device records each, returning the bytes and the file length
/// after each flush.
fn flushed_recording() -> (Vec<u8>, Vec<usize>) {
    let sink = SharedSink::default();
    let session =
        SessionInfo::live("device", &scenario("fig4", 1.0), CompensatorKind::Mmsp, 1e3, None)
            .unwrap();
    let mut mcap = McapSink::new(sink.clone(), &session, Compression::Zstd).unwrap();
    let mut ends = Vec::new();
    for chunk in 0..10 {
        for i in 0..100 {
            let k = chunk * 100 + i;
            mcap.write(k as u64, &device_record(k as f64)).unwrap();
        }
        mcap.flush().unwrap();
        ends.push(sink.len());
    }
    mcap.finish(0, 0).unwrap();
    (sink.contents(), ends)
}

#[test]
fn a_file_cut_anywhere_reads_back_every_record_flushed_before_the_cut() {
    let (bytes, ends) = flushed_recording();
    let full = Recording::from_bytes(&bytes).unwrap();
    assert!(full.complete);
    let mut last = 0;
    for cut in (ends[0]..bytes.len()).step_by(37).chain([bytes.len() - 1]) {
        let rec = Recording::from_bytes(&bytes[..cut]).unwrap();
        let n = rec.tables.get(schema::DEVICE).map_or(0, |t| t.len());
        // Cut inside the summary, the data section is whole: then it says so.
        assert!(!rec.complete || n == 1000, "cut at {cut} of {}: {n} records", bytes.len());
        let flushed = ends.iter().filter(|&&e| e <= cut).count() * 100;
        assert!(n >= flushed, "cut at {cut}: {n} records, {flushed} were flushed");
        assert!(n >= last, "a longer prefix never reads less");
        last = n;
        let t = rec.tables.get(schema::DEVICE).map(|t| t.column("t").unwrap().to_vec());
        let expected: Vec<f64> = (0..n).map(|k| k as f64).collect();
        assert_eq!(t.unwrap_or_default(), expected, "the prefix is the first records, in order");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn damaged_files_never_panic(cut in 0usize..40_000, flips in proptest::collection::vec((0usize..40_000, any::<u8>()), 0..8)) {
        let (mut bytes, _) = flushed_recording();
        for (at, value) in flips {
            let i = at % bytes.len();
            bytes[i] = value;
        }
        bytes.truncate(cut.min(bytes.len()));
        let _ = Recording::from_bytes(&bytes);
    }
}

#[test]
fn a_shared_sink_writes_per_user_topics_only_for_a_user_it_has() {
    let s = scenario("shared-walls", 1.0);
    let session = SessionInfo::live("ve", &s, CompensatorKind::Mmsp, 1e3, None).unwrap();
    let layout = record::SharedLayout::of(&s);
    assert_eq!(layout.names.len(), 3);
    assert!(layout.rigid.is_none(), "shared-walls is a probe world");
    let mut sink =
        McapSink::new_shared(Cursor::new(Vec::new()), &session, &layout, Compression::None)
            .unwrap();
    sink.write_user(2, 1, &device_record(0.001)).unwrap();
    // A node-wide record of a per-user topic, or a user the layout has not: one-line errors.
    let e = sink.write(1, &device_record(0.001)).unwrap_err().to_string();
    assert!(e.contains("/device is per user in a shared recording"), "{e}");
    let e = sink.write_user(3, 1, &device_record(0.001)).unwrap_err().to_string();
    assert!(e.contains("no channel for user 3's /device (the recording has 3 users)"), "{e}");
    // Scene parts of a world without a scene are ignored, not an error.
    sink.write_scene(1, record::ScenePart::End).unwrap();
    assert_eq!(sink.written(), 1);
}

#[test]
fn scene_parts_queued_by_a_live_loop_become_one_scene_update_per_end() {
    let s = scenario("shared-push", 1.0);
    let session = SessionInfo::live("ve", &s, CompensatorKind::Mmsp, 1e3, None).unwrap();
    let layout = record::SharedLayout::of(&s);
    let path = temp_path("scene-parts.mcap");
    let recorder =
        Recorder::create_shared(&path, &session, &layout, RecorderConfig::default()).unwrap();
    let sender = recorder.sender();
    let world = layout.rigid.clone().unwrap();
    let box_index = world.bodies.iter().position(|b| b.name == "box").unwrap() as u16;
    for k in 0..3u64 {
        let x = 0.1 * k as f64;
        let part = record::ScenePart::Body {
            index: box_index,
            position: [x, 0.0, 0.1],
            rotation: [0.0, 0.0, 0.0, 1.0],
        };
        assert!(sender.try_scene(k, part));
        let probe = |user, x_e, present| record::ScenePart::Probe { user, x_e, present };
        assert!(sender.try_scene(k, probe(1, [0.01, 0.0, 0.0], true)));
        // User 0 is not there (their probe is not drawn); parts for a body or user the world
        // does not have are ignored.
        assert!(sender.try_scene(k, probe(0, [0.0; 3], false)));
        assert!(sender.try_scene(k, probe(9, [1.0; 3], true)));
        assert!(sender.try_scene(k, record::ScenePart::End));
    }
    recorder.finish().unwrap();
    let rec = Recording::read(&path).unwrap();
    let scenes = &rec.tables["/scene"];
    assert_eq!(scenes.len(), 3);
    let x = scenes.column(&format!("entities_{box_index}.cubes_0.pose.position.x")).unwrap();
    assert_eq!(x, [0.0, 0.1, 0.2]);
    // User 1's probe is drawn at their origin plus x_e (entities: bodies, then the probes of
    // the users who are there: user 1's alone).
    let probe = world.bodies.len();
    assert!(scenes.column(&format!("entities_{}.spheres_0.pose.position.x", probe + 1)).is_none());
    let px = scenes.column(&format!("entities_{probe}.spheres_0.pose.position.x")).unwrap();
    assert!((px[0] - (layout.origins[1][0] + 0.01)).abs() < 1e-12, "{px:?}");
}
