//! Asking a shared VE which user a device is, before the device node is built.
//!
//! A device that does not say which user of a shared scene it is (`steadyhand device` without
//! `--user`, Python `DeviceNode(user=None)`) takes the next free seat. But the node it builds
//! runs *that user's* device, model (M̂ᵢ, B̂ᵢ, α), operator and τ1ᵢ — the VE's half of user i
//! uses the same M̂ᵢ, B̂ᵢ, and MMSP needs the two copies to match — so the seat must be known
//! first. [`ask_for_seat`] says Hello for any user ([`ANY_USER`]) on the device's own link (its socket,
//! sealed like the session that follows),
//! retransmitting every [`HELLO_INTERVAL`], and reads the seat from the VE's answering Hello
//! (or the reason from its Refused). The node built afterwards asks for that user with the
//! **same session id**, which the VE takes as the same device's Hello again, so the seat
//! holds.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use steadyhand_transport::Packet;
use steadyhand_transport::{ANY_USER, Body, Link, LinkError, MAX_FRAME_LEN, decode, encode_to_vec};

use crate::HostError;
use crate::NodeError;
use crate::session::HELLO_INTERVAL;

/// The seat a shared VE gave a device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Seat {
    /// The user the device is (0..users).
    pub user: u16,
    /// How many users the VE serves.
    pub users: u16,
}

/// Asks the VE at the other end of `link` for the next free user, for a device of `dof` DOF
/// looping at `rate_hz` whose session will be `session_id`; waits at most `timeout` (see the
/// module docs). Fails with the VE's reason when it refuses ([`NodeError::Refused`], e.g.
/// `server full: 2 users`), [`HostError::NoPeer`] when nothing answers, [`HostError::Recv`]
/// when a secure link's handshake is refused, and [`HostError::Interrupted`] when `stop` is
/// set.
pub fn ask_for_seat(
    link: &mut dyn Link,
    dof: u8,
    rate_hz: f64,
    session_id: u64,
    timeout: Duration,
    stop: Option<&AtomicBool>,
) -> Result<Seat, HostError> {
    let hello =
        Packet { dof, sequence: 0, sent_ns: 0, echo_ns: 0, body: Body::hello(session_id, rate_hz) };
    let frame = encode_to_vec(&hello).map_err(NodeError::from)?;
    let start = Instant::now();
    let mut buf = [0u8; MAX_FRAME_LEN];
    loop {
        if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            return Err(HostError::Interrupted);
        }
        if start.elapsed() > timeout {
            return Err(HostError::NoPeer(timeout));
        }
        match link.send(&frame) {
            // (A secure link drops it until its handshake is done: asked again below.)
            Err(e) if !e.is_transient() => return Err(HostError::Send(e)),
            _ => {}
        }
        if let Some(seat) = wait_for_answer(link, session_id, &mut buf)? {
            return seat;
        }
    }
}

/// Reads what comes over `link` for one Hello interval: the seat (or the refusal) once the
/// VE answered, `None` if it did not yet.
fn wait_for_answer(
    link: &mut dyn Link,
    session_id: u64,
    buf: &mut [u8],
) -> Result<Option<Result<Seat, HostError>>, HostError> {
    let until = Instant::now() + HELLO_INTERVAL;
    loop {
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Ok(None);
        }
        let n = match link.recv_timeout(buf, left) {
            Ok(Some(n)) => n,
            Ok(None) => return Ok(None),
            // An ICMP port unreachable from a VE not up yet, a frame too long: ask again.
            Err(e) if e.is_transient() || matches!(e, LinkError::BufferTooSmall { .. }) => {
                continue;
            }
            Err(e) => return Err(HostError::Recv(e)),
        };
        match decode(&buf[..n]).map(|p| p.body) {
            Ok(Body::Hello { user, users, .. }) if user != ANY_USER && users > 0 => {
                return Ok(Some(Ok(Seat { user, users })));
            }
            Ok(Body::Refused { session_id: refused, user, users, reason })
                if refused == session_id =>
            {
                let why = NodeError::Refused(reason.describe(user, users));
                return Ok(Some(Err(HostError::Node(why))));
            }
            // Anything else (a stale session's packet, noise) is not the answer.
            _ => {}
        }
    }
}
