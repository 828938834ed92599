//! [`HostClock`]: where a host's (and a pacer's) time comes from — the operating system's
//! monotonic clock, or, in tests, a manual one, on which a host's rules (pacing, the
//! device-clocked loop, lock step, the drain at the end) run deterministically.
//!
//! Every wait of a host goes through its clock. On the monotonic clock a wait sleeps on the
//! link ([`steadyhand_transport::Wait`]) or in the kernel; on a [`ManualClock`] nothing
//! sleeps: a wait looks at the link and moves the clock on by [`VIRTUAL_POLL`] at a time
//! until a frame comes or the wait's time is up, so a frame that is there at a virtual
//! instant is seen within [`VIRTUAL_POLL`] of it.

use std::time::Duration;

use steadyhand_transport::{Clock, ManualClock, MonotonicClock};

/// How far a wait on a manual clock moves the clock between two looks at the link.
pub const VIRTUAL_POLL: Duration = Duration::from_micros(10);

/// A clock a host waits on; see the module docs. The host's keyed channels read it too
/// (their handshake retries and re-handshakes).
pub trait HostClock: Clock + Clone + Send + 'static {
    /// Lets `d` pass: sleeps (the monotonic clock) or moves the clock on (a manual one).
    fn sleep(&self, d: Duration);

    /// Whether time passes by itself, so that a wait may sleep on a link (the monotonic
    /// clock); on a manual clock a wait polls and moves the clock on.
    fn is_real(&self) -> bool;
}

impl HostClock for MonotonicClock {
    fn sleep(&self, d: Duration) {
        std::thread::sleep(d);
    }

    fn is_real(&self) -> bool {
        true
    }
}

impl HostClock for ManualClock {
    fn sleep(&self, d: Duration) {
        self.advance(d);
    }

    fn is_real(&self) -> bool {
        false
    }
}
