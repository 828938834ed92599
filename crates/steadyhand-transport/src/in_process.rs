//! [`InProcessLink`]: two connected ends inside one process, for tests and the simulator.
//!
//! Each direction is a bounded queue of fixed-size slots allocated up front, guarded by a
//! mutex, with a condition variable for [`Link::recv_timeout`]. A send wakes the peer only
//! when it is asleep in that wait (the queue counts its sleepers under the same lock): a
//! condition variable's notification is a system call even with nobody waiting, and a peer
//! that polls ([`crate::Wait::Spin`]) would pay it on every frame. Sending to a full queue fails
//! with [`LinkError::WouldBlock`] (like a full socket buffer). The ends are `Send`, so each may
//! live on its own thread. Once one end is dropped, the other end's sends fail with
//! [`LinkError::Disconnected`], and so do its receives once the queue is drained.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crate::link::{Link, LinkError, LinkStats, MAX_FRAME_LEN};

/// Queue capacity of [`InProcessLink::pair`], in frames per direction.
pub const DEFAULT_CAPACITY: usize = 1024;

struct Slot {
    len: usize,
    bytes: [u8; MAX_FRAME_LEN],
}

struct Queue {
    frames: VecDeque<Slot>,
    capacity: usize,
    closed: bool,
    /// Receivers asleep in [`Link::recv_timeout`] on this queue.
    sleepers: usize,
}

struct Channel {
    queue: Mutex<Queue>,
    ready: Condvar,
}

impl Channel {
    fn new(capacity: usize) -> Arc<Self> {
        Arc::new(Channel {
            queue: Mutex::new(Queue {
                frames: VecDeque::with_capacity(capacity),
                capacity,
                closed: false,
                sleepers: 0,
            }),
            ready: Condvar::new(),
        })
    }

    fn lock(&self) -> MutexGuard<'_, Queue> {
        // A peer thread that panicked while holding the lock leaves a consistent queue.
        self.queue.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }
}

/// One end of an in-process link. Create both ends with [`InProcessLink::pair`].
pub struct InProcessLink {
    tx: Arc<Channel>,
    rx: Arc<Channel>,
    stats: LinkStats,
}

impl std::fmt::Debug for InProcessLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InProcessLink").field("stats", &self.stats).finish_non_exhaustive()
    }
}

impl InProcessLink {
    /// Two connected ends with [`DEFAULT_CAPACITY`] frames of buffering per direction.
    pub fn pair() -> (InProcessLink, InProcessLink) {
        Self::pair_with_capacity(DEFAULT_CAPACITY)
    }

    /// Two connected ends with `capacity` frames of buffering per direction (at least 1).
    pub fn pair_with_capacity(capacity: usize) -> (InProcessLink, InProcessLink) {
        let capacity = capacity.max(1);
        let (a_to_b, b_to_a) = (Channel::new(capacity), Channel::new(capacity));
        let a = InProcessLink {
            tx: Arc::clone(&a_to_b),
            rx: Arc::clone(&b_to_a),
            stats: LinkStats::default(),
        };
        let b = InProcessLink { tx: b_to_a, rx: a_to_b, stats: LinkStats::default() };
        (a, b)
    }

    /// Frames waiting to be received by this end.
    pub fn pending(&self) -> usize {
        self.rx.lock().frames.len()
    }
}

fn take(stats: &mut LinkStats, q: &mut Queue, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
    let Some(slot) = q.frames.pop_front() else {
        return if q.closed { Err(LinkError::Disconnected) } else { Ok(None) };
    };
    if slot.len > buf.len() {
        stats.oversize_dropped += 1;
        return Err(LinkError::BufferTooSmall { needed: slot.len, got: buf.len() });
    }
    buf[..slot.len].copy_from_slice(&slot.bytes[..slot.len]);
    stats.received += 1;
    Ok(Some(slot.len))
}

impl Drop for InProcessLink {
    fn drop(&mut self) {
        self.tx.close();
        self.rx.close();
    }
}

impl Link for InProcessLink {
    fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        if frame.len() > MAX_FRAME_LEN {
            self.stats.send_errors += 1;
            return Err(LinkError::FrameTooLarge { len: frame.len(), max: MAX_FRAME_LEN });
        }
        let mut q = self.tx.lock();
        if q.closed {
            self.stats.send_errors += 1;
            return Err(LinkError::Disconnected);
        }
        if q.frames.len() >= q.capacity {
            self.stats.send_errors += 1;
            return Err(LinkError::WouldBlock);
        }
        let mut slot = Slot { len: frame.len(), bytes: [0; MAX_FRAME_LEN] };
        slot.bytes[..frame.len()].copy_from_slice(frame);
        q.frames.push_back(slot);
        let asleep = q.sleepers > 0;
        drop(q);
        if asleep {
            self.tx.ready.notify_one();
        }
        self.stats.sent += 1;
        Ok(())
    }

    fn try_recv(&mut self, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
        let mut q = self.rx.lock();
        take(&mut self.stats, &mut q, buf)
    }

    fn recv_timeout(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> Result<Option<usize>, LinkError> {
        // A timeout beyond what an Instant can hold (Duration::MAX) waits a year instead.
        let deadline = Instant::now()
            .checked_add(timeout)
            .unwrap_or_else(|| Instant::now() + Duration::from_secs(365 * 86_400));
        let mut q = self.rx.lock();
        while q.frames.is_empty() && !q.closed {
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            // (Counted under the lock the sender pushes under: a frame sent after this sees
            // the sleeper and notifies; the wait releases the lock atomically.)
            q.sleepers += 1;
            q = self.rx.ready.wait_timeout(q, deadline - now).unwrap_or_else(|e| e.into_inner()).0;
            q.sleepers -= 1;
        }
        take(&mut self.stats, &mut q, buf)
    }

    fn stats(&self) -> LinkStats {
        self.stats
    }
}
