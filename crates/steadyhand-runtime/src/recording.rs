//! MCAP recording of a live node (`--record FILE.mcap` in the CLI, `record=` in Python): the
//! recorder, the packet tap and the per-tick records (the same signals as `--trace`, plus loop timing, link counters, watchdog events
//! and the raw packets).
//!
//! Packets are recorded by a [`TapLink`] between the endpoint and the emulator, so they are
//! the frames as the node sent them (before the emulated delay) and as they arrived; they are
//! stamped with the node time of the tick that sent or received them, which is also what the
//! packets carry in `sent_ns`.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;
use steadyhand_core::Vector;
use steadyhand_record::{
    DelayRecord, DeviceRecord, EnvironmentRecord, ForceRecord, LinkRecord, LoopRecord, Record,
    WatchdogRecord,
};
use steadyhand_record::{RecordSender, Recorder, RecorderConfig, SessionInfo, TapLink};
use steadyhand_transport::{EmulatorStats, EndpointStats, Link, LinkStats, ManualClock};

use crate::{
    DeviceNode, DeviceTick, EnvironmentNode, EnvironmentTick, HapticDevice, LinkEvent, LinkState,
    RttSummary,
};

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
}

impl NodeRecorder {
    /// Creates `path` for a node described by `session`, paced at `rate_hz`.
    pub fn create(path: &Path, session: &SessionInfo) -> Result<Self, Box<dyn std::error::Error>> {
        let recorder = Recorder::create(path, session, RecorderConfig::default())
            .map_err(|e| format!("cannot record to {}: {e}", path.display()))?;
        Ok(Self {
            sender: recorder.sender(),
            recorder,
            clock: ManualClock::new(),
            path: path.to_owned(),
            period: Duration::from_secs_f64(1.0 / session.rate_hz),
            tick: 0,
            last_start: None,
        })
    }

    /// Wraps `link` so that every frame through it is recorded.
    pub fn tap(&self, link: Box<dyn Link>) -> Box<dyn Link> {
        Box::new(TapLink::new(link, self.clock.clone(), self.sender.clone()))
    }

    /// Sets the node time that records and tapped packets are stamped with.
    pub fn set_time(&self, now: Duration) {
        self.clock.set(now);
    }

    fn now_ns(&self) -> u64 {
        use steadyhand_transport::Clock;
        u64::try_from(self.clock.now().as_nanos()).unwrap_or(u64::MAX)
    }

    /// Queues a record stamped with the current node time (never blocks).
    pub fn record(&self, record: Record) {
        self.sender.try_record(self.now_ns(), record);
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

    /// Records the link, endpoint and emulator counters (and the RTT on the device).
    pub fn link(
        &self,
        endpoint: EndpointStats,
        link: LinkStats,
        emulator: EmulatorStats,
        rtt: Option<RttSummary>,
    ) {
        let rtt = rtt.filter(|r| r.count > 0);
        self.record(Record::Link(LinkRecord {
            t: self.now_ns() as f64 / 1e9,
            packets_sent: endpoint.packets_sent,
            frames_received: endpoint.frames_received,
            state_accepted: endpoint.state.accepted,
            stale: endpoint.state.stale,
            duplicate: endpoint.state.duplicate,
            decode_errors: endpoint.decode_errors.total(),
            foreign_dropped: link.foreign_dropped,
            emulated_lost: emulator.lost,
            emulated_reordered: emulator.reordered,
            emulator_held: emulator.held,
            rtt_p50_ms: rtt.map(|r| r.p50_ms),
            rtt_p99_ms: rtt.map(|r| r.p99_ms),
        }));
    }

    /// Records a watchdog state change.
    pub fn watchdog(&self, event: &LinkEvent, gain: f64) {
        let name = |s: LinkState| match s {
            LinkState::Waiting => "waiting",
            LinkState::Connected => "connected",
            LinkState::Lost => "lost",
        };
        let code = match event.to {
            LinkState::Waiting => 0,
            LinkState::Connected => 1,
            LinkState::Lost => 2,
        };
        self.record(Record::Watchdog(WatchdogRecord {
            t: event.at.as_secs_f64(),
            from: name(event.from),
            to: name(event.to),
            state: code,
            gain,
        }));
    }

    /// Records one device tick begun at `started` (simulated time `t`, operator force `f_h`,
    /// outgoing delay `tau1`): device state, forces, delay, watchdog change, loop timing and,
    /// every [`LINK_EVERY_TICKS`], the link counters.
    #[allow(clippy::too_many_arguments)]
    pub fn device_tick<const N: usize, D: HapticDevice<N>>(
        &mut self,
        started: Instant,
        t: f64,
        tick: &DeviceTick<N>,
        f_h: &Vector<N>,
        tau1: f64,
        node: &DeviceNode<N, D>,
        emulator: EmulatorStats,
    ) {
        self.record(Record::Device(DeviceRecord {
            t,
            x_m: tick.x_m.into(),
            v_m: tick.v_m.into(),
            x_h: tick.x_h.into(),
            v_h: tick.v_h.into(),
        }));
        self.record(Record::Forces(ForceRecord {
            t,
            f_h: Some((*f_h).into()),
            f_e: None,
            f_e_recv: Some(tick.feedback.into()),
            force: Some(tick.force.into()),
            gain: Some(tick.gain),
        }));
        self.record(Record::Delays(DelayRecord { t, tau1: Some(tau1), tau2: None }));
        if let Some(event) = &tick.event {
            self.watchdog(event, tick.gain);
        }
        if self.end_tick(started) {
            self.link(node.endpoint_stats(), node.link_stats(), emulator, Some(node.rtt()));
        }
    }

    /// Records one VE tick begun at `started` (outgoing delay `tau2`): VE state, F_e, delay,
    /// loop timing and, every [`LINK_EVERY_TICKS`], the link counters.
    pub fn environment_tick<const N: usize>(
        &mut self,
        started: Instant,
        tick: &EnvironmentTick<N>,
        tau2: f64,
        node: &EnvironmentNode<N>,
        emulator: EmulatorStats,
    ) {
        if tick.active {
            let t = tick.now.as_secs_f64();
            self.record(Record::Environment(EnvironmentRecord {
                t,
                x_mr: tick.x_mr.into(),
                v_mr: tick.v_mr.into(),
                x_e: tick.x_e.into(),
                v_e: tick.v_e.into(),
            }));
            self.record(Record::Forces(ForceRecord {
                t,
                f_e: Some(tick.f_e.into()),
                ..Default::default()
            }));
            self.record(Record::Delays(DelayRecord { t, tau1: None, tau2: Some(tau2) }));
        }
        if self.end_tick(started) {
            self.link(node.endpoint_stats(), node.link_stats(), emulator, None);
        }
    }

    /// Finishes the file (blocks until the writer is done).
    pub fn finish(self) -> Result<RecordingReport, Box<dyn std::error::Error>> {
        let path = self.path;
        drop(self.sender);
        let stats = self
            .recorder
            .finish()
            .map_err(|e| format!("recording to {} failed: {e}", path.display()))?;
        Ok(RecordingReport { path, written: stats.written, dropped: stats.dropped })
    }
}
