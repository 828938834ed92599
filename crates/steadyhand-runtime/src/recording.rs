//! MCAP recording of a live node (`--record FILE.mcap` in the CLI, `record=` in Python): the
//! recorder the [`Host`](crate::host::Host) feeds with every frame it sends and receives and
//! every tick (the same signals as `--trace`, plus loop timing, link counters, watchdog events
//! and the raw packets).
//!
//! Frames and records are stamped with the node time of the tick that sent or received them,
//! which is also what the packets carry in `sent_ns`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;
use steadyhand_record::{
    DelayRecord, DeviceRecord, EnvironmentRecord, ForceRecord, FrameRecord, LINK_METADATA,
    LinkRecord, LoopRecord, Record, RecordSender, Recorder, RecorderConfig, ScenePart, SessionInfo,
    SharedLayout, WatchdogRecord,
};
use steadyhand_transport::{Clock, EmulatorStats, EndpointStats, LinkStats, ManualClock};

use crate::{DeviceTick, EnvironmentTick, LinkEvent, RttSummary};

/// Link counters are recorded every this many ticks.
pub const LINK_EVERY_TICKS: u64 = 100;

/// What the final report says about the recording.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingReport {
    /// The file.
    pub path: PathBuf,
    /// Records written.
    pub written: u64,
    /// Records dropped because the writer fell behind.
    pub dropped: u64,
}

/// A live node's recording.
pub struct NodeRecorder {
    recorder: Recorder,
    sender: RecordSender,
    clock: ManualClock,
    path: PathBuf,
    period: Duration,
    tick: u64,
    last_start: Option<Instant>,
    /// Each user's records go under `/users/{i}/` (a shared scene's VE); otherwise seat 0's
    /// are the node's own topics.
    shared: bool,
    /// It draws the world's scene on `/scene` (a shared rigid world).
    scene: bool,
}

impl NodeRecorder {
    /// Creates `path` for a node described by `session`, paced at `rate_hz`.
    pub fn create(path: &Path, session: &SessionInfo) -> Result<Self, crate::NodeError> {
        Self::open(path, session, None)
    }

    /// Creates `path` for a shared VE node of `layout`'s users (per-user topics under
    /// `/users/{i}/`, and the scene of a rigid world on `/scene`; see
    /// `steadyhand_record::shared`).
    pub fn create_shared(
        path: &Path,
        session: &SessionInfo,
        layout: &SharedLayout,
    ) -> Result<Self, crate::NodeError> {
        Self::open(path, session, Some(layout))
    }

    fn open(
        path: &Path,
        session: &SessionInfo,
        layout: Option<&SharedLayout>,
    ) -> Result<Self, crate::NodeError> {
        let period = Duration::try_from_secs_f64(1.0 / session.rate_hz)
            .ok()
            .filter(|p| !p.is_zero())
            .ok_or_else(|| {
                crate::NodeError::Record(format!(
                    "cannot record a loop at {} Hz: the rate must be positive and finite",
                    session.rate_hz
                ))
            })?;
        let config = RecorderConfig::default();
        let recorder = match layout {
            Some(layout) => Recorder::create_shared(path, session, layout, config),
            None => Recorder::create(path, session, config),
        }
        .map_err(|e| {
            crate::NodeError::Record(format!("cannot record to {}: {e}", path.display()))
        })?;
        Ok(Self {
            sender: recorder.sender(),
            recorder,
            clock: ManualClock::new(),
            path: path.to_owned(),
            period,
            tick: 0,
            last_start: None,
            shared: layout.is_some(),
            scene: layout.is_some_and(|l| l.rigid.is_some()),
        })
    }

    /// Records a frame this node sent.
    pub fn frame_sent(&self, frame: &[u8]) {
        self.record(Record::PacketSent(FrameRecord::new(frame)));
    }

    /// Records a frame this node received.
    pub fn frame_received(&self, frame: &[u8]) {
        self.record(Record::PacketReceived(FrameRecord::new(frame)));
    }

    /// Sets the node time that records and tapped packets are stamped with.
    pub fn set_time(&self, now: Duration) {
        self.clock.set(now);
    }

    fn now_ns(&self) -> u64 {
        u64::try_from(self.clock.now().as_nanos()).unwrap_or(u64::MAX)
    }

    /// Queues a record stamped with the current node time (never blocks).
    pub fn record(&self, record: Record) {
        self.sender.try_record(self.now_ns(), record);
    }

    /// Queues a record of seat `seat`: of user `seat` in a shared recording, of the node
    /// otherwise.
    fn record_for(&self, seat: usize, record: Record) {
        if self.shared {
            let user = u16::try_from(seat).unwrap_or(u16::MAX);
            self.sender.try_record_user(user, self.now_ns(), record);
        } else {
            self.sender.try_record(self.now_ns(), record);
        }
    }

    /// Queues one part of a shared rigid world's scene (never blocks, never allocates).
    pub fn scene(&self, part: ScenePart) {
        self.sender.try_scene(self.now_ns(), part);
    }

    /// Whether this tick draws the scene: a recording of a shared rigid world, every
    /// [`SCENE_EVERY`](steadyhand_record::shared::SCENE_EVERY) ticks.
    pub fn scene_due(&self) -> bool {
        self.scene && self.tick.is_multiple_of(steadyhand_record::shared::SCENE_EVERY as u64)
    }

    /// Starts a tick at node time `now`: returns when its work started.
    pub fn begin_tick(&mut self, now: Duration) -> Instant {
        self.set_time(now);
        Instant::now()
    }

    /// Ends the tick begun at `started`: records its timing; returns whether the link
    /// counters are due this tick.
    pub fn end_tick(&mut self, started: Instant) -> bool {
        let end = Instant::now();
        let us = |d: Duration| d.as_secs_f64() * 1e6;
        let period = self.last_start.map_or(self.period, |p| started - p);
        self.last_start = Some(started);
        let t = self.now_ns() as f64 / 1e9;
        self.record(Record::Loop(LoopRecord {
            t,
            tick: self.tick,
            period_us: us(period),
            period_error_us: us(period.abs_diff(self.period)),
            compute_us: us(end - started),
        }));
        self.tick += 1;
        self.tick % LINK_EVERY_TICKS == 1
    }

    /// Records seat `seat`'s link, endpoint and emulator counters (and the RTT on the
    /// device).
    pub fn link(
        &self,
        seat: usize,
        endpoint: EndpointStats,
        link: LinkStats,
        emulator: EmulatorStats,
        rtt: Option<RttSummary>,
    ) {
        let rtt = rtt.filter(|r| r.count > 0);
        self.record_for(
            seat,
            Record::Link(LinkRecord {
                t: self.now_ns() as f64 / 1e9,
                packets_sent: endpoint.packets_sent,
                frames_received: endpoint.frames_received,
                state_accepted: endpoint.state.accepted,
                stale: endpoint.state.stale,
                duplicate: endpoint.state.duplicate,
                decode_errors: endpoint.decode_errors.total(),
                foreign_dropped: link.dropped_foreign,
                emulated_lost: emulator.lost,
                emulated_reordered: emulator.reordered,
                emulator_held: emulator.held,
                authenticated: u64::from(link.authenticated),
                handshakes: link.handshakes,
                dropped_unauthenticated: link.dropped_unauthenticated,
                dropped_replayed: link.dropped_replayed,
                peers_refused: link.peers_refused,
                peers_unreadable: link.peers_unreadable,
                rtt_p50_ms: rtt.map(|r| r.p50_ms),
                rtt_p99_ms: rtt.map(|r| r.p99_ms),
            }),
        );
    }

    /// Records a watchdog state change at time `t` (the same time base as the tick's other
    /// records).
    pub fn watchdog(&self, t: f64, event: &LinkEvent, gain: f64) {
        self.record(Record::Watchdog(WatchdogRecord {
            t,
            from: event.from.as_str(),
            to: event.to.as_str(),
            state: event.to.code(),
            gain,
        }));
    }

    /// Records one device tick (outgoing delay `tau1`): device state, forces, delay and the
    /// watchdog change, if any. Their `t` is the device's model time `tick · dt` (the
    /// simulator's time base, so `inspect` compares a live trace with a simulation); the
    /// records' log time is node time, like every record's.
    pub fn device_tick<const N: usize>(&self, tick: &DeviceTick<N>, dt: f64, tau1: f64) {
        let t = tick.tick as f64 * dt;
        self.record(Record::Device(DeviceRecord {
            t,
            x_m: tick.x_m.into(),
            v_m: tick.v_m.into(),
            x_h: tick.x_h.into(),
            v_h: tick.v_h.into(),
        }));
        self.record(Record::Forces(ForceRecord {
            t,
            f_h: tick.f_h.map(Into::into),
            f_e: None,
            f_e_recv: Some(tick.f_e_recv.into()),
            force: Some(tick.force.into()),
            gain: Some(tick.gain),
        }));
        self.record(Record::Delays(DelayRecord { t, tau1: Some(tau1), tau2: None }));
        if let Some(event) = &tick.event {
            self.watchdog(t, event, tick.gain);
        }
    }

    /// Records user `user`'s VE tick (outgoing delay `tau2`): VE state, F_e and delay, when
    /// their device session is active.
    pub fn environment_tick<const N: usize>(
        &self,
        user: usize,
        tick: &EnvironmentTick<N>,
        tau2: f64,
    ) {
        if !tick.active {
            return;
        }
        let t = tick.now.as_secs_f64();
        self.record_for(
            user,
            Record::Environment(EnvironmentRecord {
                t,
                x_mr: tick.x_mr.into(),
                v_mr: tick.v_mr.into(),
                x_e: tick.x_e.into(),
                v_e: tick.v_e.into(),
            }),
        );
        self.record_for(
            user,
            Record::Forces(ForceRecord { t, f_e: Some(tick.f_e.into()), ..Default::default() }),
        );
        self.record_for(user, Record::Delays(DelayRecord { t, tau1: None, tau2: Some(tau2) }));
    }

    /// Finishes the file (blocks until the writer is done). `link`, the link's final
    /// counters, becomes the [`LINK_METADATA`] record: whether the datagrams were sealed, how
    /// the handshake ended ([`handshake_outcome`]) and what was dropped.
    pub fn finish(self, link: Option<&LinkStats>) -> Result<RecordingReport, crate::NodeError> {
        let path = self.path;
        drop(self.sender);
        let metadata = link
            .map(|l| BTreeMap::from([(LINK_METADATA.to_owned(), link_metadata(l))]))
            .unwrap_or_default();
        let stats = self.recorder.finish_with(metadata).map_err(|e| {
            crate::NodeError::Record(format!("recording to {} failed: {e}", path.display()))
        })?;
        Ok(RecordingReport { path, written: stats.written, dropped: stats.dropped })
    }
}

/// How a session's secure handshake ended, from its link's final counters: `none` (the
/// datagrams were not sealed: `--insecure`, iceoryx2), `completed` (at least once),
/// `refused: peer key not authorised`, `refused: unreadable` (another key or pre-shared key),
/// or `not completed` (nobody answered).
pub fn handshake_outcome(link: &LinkStats) -> &'static str {
    if !link.authenticated {
        "none"
    } else if link.handshakes > 0 {
        "completed"
    } else if link.peers_refused > 0 {
        "refused: peer key not authorised"
    } else if link.peers_unreadable > 0 {
        "refused: unreadable"
    } else {
        "not completed"
    }
}

/// The [`LINK_METADATA`] record of a link's final counters.
fn link_metadata(link: &LinkStats) -> BTreeMap<String, String> {
    let count = |name: &str, n: u64| (name.to_owned(), n.to_string());
    BTreeMap::from([
        ("authenticated".to_owned(), link.authenticated.to_string()),
        ("handshake".to_owned(), handshake_outcome(link).to_owned()),
        count("handshakes", link.handshakes),
        count("dropped_unauthenticated", link.dropped_unauthenticated),
        count("dropped_replayed", link.dropped_replayed),
        count("peers_refused", link.peers_refused),
        count("peers_unreadable", link.peers_unreadable),
        count("dropped_foreign", link.dropped_foreign),
        count("sent", link.sent),
        count("received", link.received),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_handshake_outcome_names_how_a_sealed_session_began_or_did_not() {
        let sealed = LinkStats { authenticated: true, ..LinkStats::default() };
        let cases = [
            (LinkStats { handshakes: 1, ..LinkStats::default() }, "none"),
            (sealed, "not completed"),
            (LinkStats { handshakes: 2, peers_refused: 1, ..sealed }, "completed"),
            (LinkStats { peers_refused: 3, ..sealed }, "refused: peer key not authorised"),
            (LinkStats { peers_unreadable: 3, ..sealed }, "refused: unreadable"),
        ];
        for (link, outcome) in cases {
            assert_eq!(handshake_outcome(&link), outcome, "{link:?}");
            assert_eq!(link_metadata(&link)["handshake"], outcome);
        }
        let m = link_metadata(&LinkStats { dropped_replayed: 7, dropped_foreign: 9, ..sealed });
        assert_eq!((m["dropped_replayed"].as_str(), m["dropped_foreign"].as_str()), ("7", "9"));
        assert_eq!(m["authenticated"], "true");
    }
}
