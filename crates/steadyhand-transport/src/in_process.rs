//! [`InProcessLink`]: two connected ends inside one process, for tests, benches and apps that
//! run both nodes on threads of one process.
//!
//! Each direction is a bounded queue of fixed-size slots allocated up front, guarded by a
//! mutex, with a condition variable for [`Link::recv_timeout`]. A send wakes the peer only
//! when it is asleep in that wait (the queue counts its sleepers under the same lock): a
//! condition variable's notification is a system call even with nobody waiting, and a peer
//! that polls ([`crate::Wait::Spin`]) would pay it on every frame. Sending to a full queue fails
//! with [`LinkError::WouldBlock`] (like a full socket buffer). The ends are `Send`, so each may
//! live on its own thread. Once one end is dropped, the other end's sends fail with
//! [`LinkError::Disconnected`], and so do its receives once the queue is drained.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crate::link::{Link, LinkError, LinkStats, MAX_FRAME_LEN};

/// Queue capacity of [`InProcessLink::pair`], in frames per direction.
pub const DEFAULT_CAPACITY: usize = 1024;

/// A bounded queue of frames, written in place: every slot is allocated when the link is made
/// (zeroed pages the system maps on first use), and a frame is copied once into its slot and
/// once out of it.
struct Queue {
    /// The slots' bytes; a frame fills the front of its slot.
    bytes: Vec<[u8; MAX_FRAME_LEN]>,
    /// Each slot's frame length.
    lens: Vec<usize>,
    /// The oldest frame's slot.
    head: usize,
    /// Frames waiting.
    len: usize,
    closed: bool,
    /// Receivers asleep in [`Link::recv_timeout`] on this queue.
    sleepers: usize,
}

impl Queue {
    fn new(capacity: usize) -> Self {
        Queue {
            bytes: vec![[0; MAX_FRAME_LEN]; capacity],
            lens: vec![0; capacity],
            head: 0,
            len: 0,
            closed: false,
            sleepers: 0,
        }
    }

    fn capacity(&self) -> usize {
        self.lens.len()
    }

    /// Queues `frame` (at most [`MAX_FRAME_LEN`] bytes); false if the queue is full.
    fn push(&mut self, frame: &[u8]) -> bool {
        if self.len == self.capacity() {
            return false;
        }
        let slot = wrap(self.head + self.len, self.capacity());
        self.bytes[slot][..frame.len()].copy_from_slice(frame);
        self.lens[slot] = frame.len();
        self.len += 1;
        true
    }

    /// The oldest frame, if any: its slot and length, not yet taken ([`Queue::pop`]).
    fn front(&self) -> Option<(&[u8; MAX_FRAME_LEN], usize)> {
        (self.len > 0).then(|| (&self.bytes[self.head], self.lens[self.head]))
    }

    /// Drops the oldest frame (there is one).
    fn pop(&mut self) {
        self.head = wrap(self.head + 1, self.capacity());
        self.len -= 1;
    }
}

/// `index` (less than twice `capacity`) as a slot: a compare where `%` would divide.
fn wrap(index: usize, capacity: usize) -> usize {
    if index >= capacity { index - capacity } else { index }
}

struct Channel {
    queue: Mutex<Queue>,
    ready: Condvar,
}

impl Channel {
    fn new(capacity: usize) -> Arc<Self> {
        Arc::new(Channel { queue: Mutex::new(Queue::new(capacity)), ready: Condvar::new() })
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
        self.rx.lock().len
    }
}

fn take(stats: &mut LinkStats, q: &mut Queue, buf: &mut [u8]) -> Result<Option<usize>, LinkError> {
    let Some((bytes, len)) = q.front() else {
        return if q.closed { Err(LinkError::Disconnected) } else { Ok(None) };
    };
    let taken = if len > buf.len() {
        stats.dropped_oversize += 1;
        Err(LinkError::BufferTooSmall { needed: len, got: buf.len() })
    } else {
        buf[..len].copy_from_slice(&bytes[..len]);
        stats.received += 1;
        Ok(Some(len))
    };
    q.pop();
    taken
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
        if !q.push(frame) {
            self.stats.send_errors += 1;
            return Err(LinkError::WouldBlock);
        }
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
        let deadline = crate::link::deadline_after(timeout);
        let mut q = self.rx.lock();
        while q.len == 0 && !q.closed {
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
