//! [`TapLink`]: a [`Link`] wrapper that records every frame it carries.

use std::time::Duration;

use steadyhand_transport::Clock;
use steadyhand_transport::link::{Link, LinkError, LinkStats};

use super::schema::{FrameRecord, Record};
use super::writer::RecordSender;

/// Wraps a link and hands a copy of every frame sent through it (on success) and every frame
/// received from it to a recorder, on [`super::schema::PACKETS_TX`] and
/// [`super::schema::PACKETS_RX`], stamped with `clock`'s reading in ns.
///
/// Put it between the [`steadyhand_transport::Endpoint`] and the link (or the emulator) to record the
/// frames as the node sends and receives them; give it the node's clock (a
/// [`steadyhand_transport::ManualClock`] set to the node time each tick stamps frames with the tick they
/// belong to, the same time the packets carry in `sent_ns`). Recording never blocks and never
/// fails the link: a frame the recorder has no room for is counted as dropped there.
pub struct TapLink<L: Link, C: Clock> {
    inner: L,
    clock: C,
    recorder: RecordSender,
}

impl<L: Link, C: Clock> std::fmt::Debug for TapLink<L, C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TapLink").field("stats", &self.inner.stats()).finish_non_exhaustive()
    }
}

impl<L: Link, C: Clock> TapLink<L, C> {
    /// Taps `inner`, stamping frames with `clock`.
    pub fn new(inner: L, clock: C, recorder: RecordSender) -> Self {
        Self { inner, clock, recorder }
    }

    /// The wrapped link.
    pub fn inner(&self) -> &L {
        &self.inner
    }

    /// Unwraps the link.
    pub fn into_inner(self) -> L {
        self.inner
    }

    fn now_ns(&self) -> u64 {
        u64::try_from(self.clock.now().as_nanos()).unwrap_or(u64::MAX)
    }

    fn received(&self, buf: &[u8], got: Option<usize>) {
        if let Some(n) = got {
            let frame = FrameRecord::new(&buf[..n.min(buf.len())]);
            self.recorder.try_record(self.now_ns(), Record::PacketReceived(frame));
        }
    }
}

impl<L: Link, C: Clock> Link for TapLink<L, C> {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        self.inner.send(frame)?;
        self.recorder.try_record(self.now_ns(), Record::PacketSent(FrameRecord::new(frame)));
        Ok(())
    }

    fn try_recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        let got = self.inner.try_recv(buf)?;
        self.received(buf, got);
        Ok(got)
    }

    fn recv_timeout(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<usize>, LinkError> {
        let got = self.inner.recv_timeout(buf, timeout)?;
        self.received(buf, got);
        Ok(got)
    }

    fn stats(&self) -> LinkStats {
        self.inner.stats()
    }

    fn closing(&mut self) {
        self.inner.closing()
    }
}
