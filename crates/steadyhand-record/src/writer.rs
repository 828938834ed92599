//! Writing recordings: [`McapSink`] (one MCAP file, written in the caller's thread) and
//! [`Recorder`] (a writer thread behind a bounded queue, for live loops).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mcap::records::{MessageHeader, Metadata};

use super::schema::{self, Record, RecorderRecord, TOPICS};
use super::shared::{SceneBuilder, ScenePart, SharedLayout, user_topic};
use super::{Compression, RecordError, RecorderConfig, SessionInfo};

/// Name of the metadata record with the session (scenario, compensator, versions, seed).
pub const SESSION_METADATA: &str = "steadyhand.session";
/// Name of the metadata record the recorder writes when it finishes: `written`, `dropped`,
/// `queue_capacity`.
pub const RECORDER_METADATA: &str = "steadyhand.recorder";
/// Name of the metadata record a live node writes when its session ends: `security`, the
/// `handshake` outcome and the link's final counters (see the runtime's `NodeRecorder`).
pub const LINK_METADATA: &str = "steadyhand.link";

/// Counts of a finished recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RecordingStats {
    /// Records written to the file.
    pub written: u64,
    /// Records dropped because the queue was full (or the writer had failed).
    pub dropped: u64,
}

pub(crate) fn mcap_options(compression: Compression) -> mcap::WriteOptions {
    let options = mcap::WriteOptions::new()
        .library(format!("steadyhand {}", env!("CARGO_PKG_VERSION")))
        // Buffer each chunk in memory and write it whole: a crash then leaves whole chunks
        // on disk, never one whose header was not patched yet.
        .disable_seeking(true)
        // One thread: the writer thread must not compete with the loop for the cores.
        .compression_threads(0);
    options.compression(match compression {
        Compression::None => None,
        Compression::Zstd => Some(mcap::Compression::Zstd),
        Compression::Lz4 => Some(mcap::Compression::Lz4),
    })
}

/// One MCAP file with every steadyhand channel, written in the caller's thread.
///
/// Creating it writes the header, the session metadata, every schema and channel, and
/// flushes, so even a file whose writer dies at once names its session. A shared recording
/// ([`McapSink::new_shared`]) has one channel per user for each per-user topic and, for a
/// rigid world, the scene ([`crate::shared`]).
pub struct McapSink<W: Write + Seek> {
    writer: mcap::Writer<W>,
    /// Channel id per node topic: `TOPICS` in order, then packets tx, packets rx; `None` for
    /// a per-user topic of a shared recording.
    channels: [Option<u16>; TOPICS.len() + 2],
    /// A shared recording's channel ids, per user and per topic of `TOPICS`.
    user_channels: Vec<[Option<u16>; TOPICS.len()]>,
    /// Message sequence number per channel id.
    sequence: Vec<u32>,
    scene: Option<SceneBuilder>,
    buf: Vec<u8>,
    written: u64,
    last_log_time: u64,
}

impl<W: Write + Seek> std::fmt::Debug for McapSink<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapSink").field("written", &self.written).finish_non_exhaustive()
    }
}

fn channel_index(topic: &str) -> usize {
    match topic {
        schema::PACKETS_TX => TOPICS.len(),
        schema::PACKETS_RX => TOPICS.len() + 1,
        _ => TOPICS.iter().position(|t| t.name == topic).expect("records name known topics"),
    }
}

impl McapSink<BufWriter<File>> {
    /// Creates (truncates) the file at `path`.
    pub fn create(
        path: &Path,
        session: &SessionInfo,
        compression: Compression,
    ) -> Result<Self, RecordError> {
        Self::new(create_file(path)?, session, compression)
    }

    /// Creates (truncates) the file at `path` for a shared recording of `layout`'s users.
    pub fn create_shared(
        path: &Path,
        session: &SessionInfo,
        layout: &SharedLayout,
        compression: Compression,
    ) -> Result<Self, RecordError> {
        Self::new_shared(create_file(path)?, session, layout, compression)
    }
}

fn create_file(path: &Path) -> Result<BufWriter<File>, RecordError> {
    let file =
        File::create(path).map_err(|source| RecordError::Io { path: path.to_owned(), source })?;
    Ok(BufWriter::new(file))
}

impl<W: Write + Seek> McapSink<W> {
    /// Starts a recording on `out`.
    pub fn new(
        out: W,
        session: &SessionInfo,
        compression: Compression,
    ) -> Result<Self, RecordError> {
        Self::open(out, session, None, compression)
    }

    /// Starts a shared recording of `layout`'s users on `out`: the per-user topics under
    /// `/users/{i}/`, the others (loop timing, recorder counters, packets) once, the scene
    /// for a rigid world, and the [`crate::shared::USERS_METADATA`] record naming the users.
    pub fn new_shared(
        out: W,
        session: &SessionInfo,
        layout: &SharedLayout,
        compression: Compression,
    ) -> Result<Self, RecordError> {
        Self::open(out, session, Some(layout), compression)
    }

    fn open(
        out: W,
        session: &SessionInfo,
        shared: Option<&SharedLayout>,
        compression: Compression,
    ) -> Result<Self, RecordError> {
        let mut writer = mcap_options(compression).create(out)?;
        writer.write_metadata(&Metadata {
            name: SESSION_METADATA.to_owned(),
            metadata: session.to_metadata(),
        })?;
        if let Some(layout) = shared {
            writer.write_metadata(&layout.metadata())?;
        }
        let dof = usize::from(session.dof);
        let users = shared.map_or(0, |l| l.names.len());
        let mut channels = [None; TOPICS.len() + 2];
        let mut user_channels = vec![[None; TOPICS.len()]; users];
        let no_metadata = BTreeMap::new();
        for (i, topic) in TOPICS.iter().enumerate() {
            let schema = serde_json::to_vec(&topic.json_schema(dof))
                .map_err(|e| RecordError::Format(format!("schema of {}: {e}", topic.name)))?;
            let schema_id =
                writer.add_schema(topic.schema_name, schema::JSON_SCHEMA_ENCODING, &schema)?;
            if shared.is_some() && topic.per_user {
                for (user, c) in user_channels.iter_mut().enumerate() {
                    c[i] = Some(writer.add_channel(
                        schema_id,
                        &user_topic(user, topic.name),
                        schema::JSON_ENCODING,
                        &no_metadata,
                    )?);
                }
            } else {
                channels[i] = Some(writer.add_channel(
                    schema_id,
                    topic.name,
                    schema::JSON_ENCODING,
                    &no_metadata,
                )?);
            }
        }
        let wire = writer.add_schema(
            schema::WIRE_SCHEMA_NAME,
            schema::WIRE_ENCODING,
            schema::WIRE_SCHEMA_TEXT.as_bytes(),
        )?;
        for (i, (topic, direction)) in
            [(schema::PACKETS_TX, "tx"), (schema::PACKETS_RX, "rx")].into_iter().enumerate()
        {
            let metadata = BTreeMap::from([
                ("direction".to_owned(), direction.to_owned()),
                ("wire_version".to_owned(), steadyhand_transport::packet::VERSION.to_string()),
            ]);
            channels[TOPICS.len() + i] =
                Some(writer.add_channel(wire, topic, schema::WIRE_ENCODING, &metadata)?);
        }
        let scene = match shared {
            Some(layout) => SceneBuilder::open(&mut writer, layout)?,
            None => None,
        };
        writer.flush()?;
        Ok(Self {
            writer,
            channels,
            user_channels,
            sequence: Vec::new(),
            scene,
            buf: Vec::with_capacity(1024),
            written: 0,
            last_log_time: 0,
        })
    }

    /// Records written so far.
    pub fn written(&self) -> u64 {
        self.written
    }

    fn write_bytes(&mut self, channel_id: u16, log_time: u64) -> Result<(), RecordError> {
        let i = usize::from(channel_id);
        if self.sequence.len() <= i {
            self.sequence.resize(i + 1, 0);
        }
        self.sequence[i] = self.sequence[i].wrapping_add(1);
        let header = MessageHeader {
            channel_id,
            sequence: self.sequence[i],
            log_time,
            publish_time: log_time,
        };
        self.writer.write_to_known_channel(&header, &self.buf)?;
        self.last_log_time = self.last_log_time.max(log_time);
        Ok(())
    }

    fn encode(&mut self, record: &Record) -> Result<(), RecordError> {
        self.buf.clear();
        record
            .encode(&mut self.buf)
            .map_err(|e| RecordError::Format(format!("encoding a {} record: {e}", record.topic())))
    }

    /// Writes one record of the node with `log_time` (ns). In a shared recording a per-user
    /// topic's record needs its user ([`McapSink::write_user`]).
    pub fn write(&mut self, log_time: u64, record: &Record) -> Result<(), RecordError> {
        let Some(channel) = self.channels[channel_index(record.topic())] else {
            return Err(RecordError::Format(format!(
                "{} is per user in a shared recording: record it for a user",
                record.topic()
            )));
        };
        self.encode(record)?;
        self.write_bytes(channel, log_time)?;
        self.written += 1;
        Ok(())
    }

    /// Writes one record of user `user` of a shared recording with `log_time` (ns), on that
    /// user's channel of the record's topic.
    pub fn write_user(
        &mut self,
        user: usize,
        log_time: u64,
        record: &Record,
    ) -> Result<(), RecordError> {
        let channel = self
            .user_channels
            .get(user)
            .and_then(|c| c.get(channel_index(record.topic())).copied().flatten())
            .ok_or_else(|| {
                RecordError::Format(format!(
                    "no channel for user {user}'s {} (the recording has {} users)",
                    record.topic(),
                    self.user_channels.len()
                ))
            })?;
        self.encode(record)?;
        self.write_bytes(channel, log_time)?;
        self.written += 1;
        Ok(())
    }

    /// Adds one part of a scene to a shared recording of a rigid world; the scene's
    /// [`ScenePart::End`] writes it on [`crate::scene::SCENE`] with `log_time` (ns). A
    /// recording without a scene ignores the parts.
    pub fn write_scene(&mut self, log_time: u64, part: ScenePart) -> Result<(), RecordError> {
        let Some(scene) = self.scene.as_mut() else { return Ok(()) };
        if !scene.add(part) {
            return Ok(());
        }
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &scene.message(log_time))
            .map_err(|e| RecordError::Format(format!("encoding the scene: {e}")))?;
        let channel = scene.channel;
        self.write_bytes(channel, log_time)?;
        self.written += 1;
        Ok(())
    }

    /// Writes a [`schema::RECORDER`] message with these counts, stamped with the newest log
    /// time written so far.
    pub fn write_stats(&mut self, dropped: u64, queue_capacity: u64) -> Result<(), RecordError> {
        let stats = RecorderRecord {
            t: self.last_log_time as f64 / 1e9,
            written: self.written,
            dropped,
            queue_capacity,
        };
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &stats)
            .map_err(|e| RecordError::Format(format!("encoding recorder stats: {e}")))?;
        let channel = self.channels[channel_index(schema::RECORDER)].expect("never per user");
        self.write_bytes(channel, self.last_log_time)
    }

    /// Ends the open chunk and flushes it to the file: every message so far is on disk and
    /// survives the process being killed.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        Ok(self.writer.flush()?)
    }

    /// Writes a metadata record (e.g. [`LINK_METADATA`]).
    pub fn write_metadata(&mut self, metadata: &Metadata) -> Result<(), RecordError> {
        Ok(self.writer.write_metadata(metadata)?)
    }

    /// Writes the final counts (a [`schema::RECORDER`] message and the
    /// [`RECORDER_METADATA`] record), the summary and the footer.
    pub fn finish(
        mut self,
        dropped: u64,
        queue_capacity: u64,
    ) -> Result<RecordingStats, RecordError> {
        self.write_stats(dropped, queue_capacity)?;
        let written = self.written;
        self.writer.write_metadata(&Metadata {
            name: RECORDER_METADATA.to_owned(),
            metadata: BTreeMap::from([
                ("written".to_owned(), written.to_string()),
                ("dropped".to_owned(), dropped.to_string()),
                ("queue_capacity".to_owned(), queue_capacity.to_string()),
            ]),
        })?;
        self.writer.finish()?;
        Ok(RecordingStats { written, dropped })
    }
}

// Records travel by value, so that queueing one never allocates; the size is the point.
#[allow(clippy::large_enum_variant)]
enum Message {
    Record(u64, Record),
    /// A record of one user of a shared recording.
    User(u64, u16, Record),
    Scene(u64, ScenePart),
    /// The end, with metadata records to write before the final counts.
    Finish(Vec<Metadata>),
}

/// The non-blocking side of a [`Recorder`]: cheap to clone, one per producer (the loop, a
/// [`super::TapLink`]).
#[derive(Debug, Clone)]
pub struct RecordSender {
    tx: SyncSender<Message>,
    dropped: Arc<AtomicU64>,
}

impl std::fmt::Debug for Message {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Message::Record(t, r) => write!(f, "Record({t}, {})", r.topic()),
            Message::User(t, user, r) => write!(f, "User({t}, {user}, {})", r.topic()),
            Message::Scene(t, _) => write!(f, "Scene({t})"),
            Message::Finish(_) => f.write_str("Finish"),
        }
    }
}

impl RecordSender {
    /// Queues `record` with log time `log_time` (ns) if there is room, and returns whether
    /// it was queued. Never blocks and never allocates: when the queue is full (the writer
    /// fell behind) or the writer has stopped, the record is dropped and counted.
    pub fn try_record(&self, log_time: u64, record: Record) -> bool {
        self.try_send(Message::Record(log_time, record))
    }

    /// [`RecordSender::try_record`] for user `user` of a shared recording (on that user's
    /// channel of the record's topic).
    pub fn try_record_user(&self, user: u16, log_time: u64, record: Record) -> bool {
        self.try_send(Message::User(log_time, user, record))
    }

    /// Queues one part of a scene (see [`McapSink::write_scene`]) like
    /// [`RecordSender::try_record`]: never blocks, never allocates.
    pub fn try_scene(&self, log_time: u64, part: ScenePart) -> bool {
        self.try_send(Message::Scene(log_time, part))
    }

    fn try_send(&self, message: Message) -> bool {
        match self.tx.try_send(message) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Records dropped so far (by every sender of the same recorder).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// A recording written by a background thread. See the [module docs](super).
///
/// [`Recorder::sender`] gives the non-blocking handle the loop uses; [`Recorder::finish`]
/// (or dropping the recorder) writes what is queued, the final counts and the summary.
pub struct Recorder {
    sender: RecordSender,
    thread: Option<JoinHandle<Result<RecordingStats, RecordError>>>,
    path: Option<PathBuf>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("dropped", &self.sender.dropped())
            .finish_non_exhaustive()
    }
}

impl Recorder {
    /// Creates the file at `path` and starts the writer thread.
    pub fn create(
        path: impl AsRef<Path>,
        session: &SessionInfo,
        config: RecorderConfig,
    ) -> Result<Self, RecordError> {
        let path = path.as_ref();
        config.validate()?;
        let sink = McapSink::create(path, session, config.compression)?;
        let mut recorder = Self::start(sink, config)?;
        recorder.path = Some(path.to_owned());
        Ok(recorder)
    }

    /// [`Recorder::create`] for a shared recording of `layout`'s users
    /// ([`McapSink::new_shared`]).
    pub fn create_shared(
        path: impl AsRef<Path>,
        session: &SessionInfo,
        layout: &SharedLayout,
        config: RecorderConfig,
    ) -> Result<Self, RecordError> {
        let path = path.as_ref();
        config.validate()?;
        let sink = McapSink::create_shared(path, session, layout, config.compression)?;
        let mut recorder = Self::start(sink, config)?;
        recorder.path = Some(path.to_owned());
        Ok(recorder)
    }

    /// Starts a writer thread over an already created sink (any `Write + Seek` destination,
    /// e.g. to test a writer that stalls).
    pub fn start<W: Write + Seek + Send + 'static>(
        sink: McapSink<W>,
        config: RecorderConfig,
    ) -> Result<Self, RecordError> {
        config.validate()?;
        let (tx, rx) = sync_channel(config.queue_capacity);
        let dropped = Arc::new(AtomicU64::new(0));
        let counter = Arc::clone(&dropped);
        let thread = std::thread::Builder::new()
            .name("steadyhand-recorder".into())
            .spawn(move || write_loop(sink, rx, counter, config))
            .map_err(|e| RecordError::Format(format!("cannot start the writer thread: {e}")))?;
        Ok(Self { sender: RecordSender { tx, dropped }, thread: Some(thread), path: None })
    }

    /// A non-blocking handle for producers.
    pub fn sender(&self) -> RecordSender {
        self.sender.clone()
    }

    /// [`RecordSender::try_record`] on this recorder's own handle.
    pub fn try_record(&self, log_time: u64, record: Record) -> bool {
        self.sender.try_record(log_time, record)
    }

    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.sender.dropped()
    }

    /// The file being written, if the recorder created one.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// Writes everything queued before this call, then the final counts, the summary and the
    /// footer; returns the counts. Records offered after this call are dropped. Blocks until
    /// the writer is done (not for use inside the loop).
    pub fn finish(self) -> Result<RecordingStats, RecordError> {
        self.finish_with(BTreeMap::new())
    }

    /// [`Recorder::finish`], writing a metadata record per entry of `metadata` (name → map;
    /// what is only known at the end, e.g. [`LINK_METADATA`]) before the final counts.
    pub fn finish_with(
        mut self,
        metadata: BTreeMap<String, BTreeMap<String, String>>,
    ) -> Result<RecordingStats, RecordError> {
        self.stop(
            metadata.into_iter().map(|(name, metadata)| Metadata { name, metadata }).collect(),
        )
    }

    fn stop(&mut self, metadata: Vec<Metadata>) -> Result<RecordingStats, RecordError> {
        let Some(thread) = self.thread.take() else {
            return Ok(RecordingStats::default());
        };
        // Blocking send: waits for room behind the queued records. It fails only if the
        // writer thread has already ended (after an error), which join reports.
        let _ = self.sender.tx.send(Message::Finish(metadata));
        thread.join().map_err(|_| RecordError::WriterPanicked)?
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = self.stop(Vec::new());
    }
}

fn write_loop<W: Write + Seek>(
    mut sink: McapSink<W>,
    rx: Receiver<Message>,
    dropped: Arc<AtomicU64>,
    config: RecorderConfig,
) -> Result<RecordingStats, RecordError> {
    let capacity = config.queue_capacity as u64;
    let mut next_flush = Instant::now() + config.flush_interval;
    let mut dirty = false;
    let mut last_words = Vec::new();
    loop {
        let wait = next_flush.saturating_duration_since(Instant::now());
        match rx.recv_timeout(wait.max(Duration::from_micros(1))) {
            Ok(Message::Finish(metadata)) => {
                last_words = metadata;
                break;
            }
            Err(RecvTimeoutError::Disconnected) => break,
            Ok(message) => {
                write_message(&mut sink, message)?;
                dirty = true;
            }
            Err(RecvTimeoutError::Timeout) => {}
        }
        if Instant::now() >= next_flush {
            // The drop count goes into the file at every flush, so a crash leaves it too.
            if dirty || dropped.load(Ordering::Relaxed) > 0 {
                sink.write_stats(dropped.load(Ordering::Relaxed), capacity)?;
            }
            sink.flush()?;
            dirty = false;
            next_flush = Instant::now() + config.flush_interval;
        }
    }
    // Write what other senders queued meanwhile, then drop the receiver: records offered
    // from now on fail to queue and count as dropped.
    while let Ok(message) = rx.try_recv() {
        write_message(&mut sink, message)?;
    }
    drop(rx);
    for m in &last_words {
        sink.write_metadata(m)?;
    }
    sink.finish(dropped.load(Ordering::Relaxed), capacity)
}

fn write_message<W: Write + Seek>(
    sink: &mut McapSink<W>,
    message: Message,
) -> Result<(), RecordError> {
    match message {
        Message::Record(log_time, record) => sink.write(log_time, &record),
        Message::User(log_time, user, record) => {
            sink.write_user(usize::from(user), log_time, &record)
        }
        Message::Scene(log_time, part) => sink.write_scene(log_time, part),
        Message::Finish(_) => Ok(()),
    }
}
