//! [`ReplayWindow`]: the sliding anti-replay window of DTLS (RFC 9147 §4.5.1) over the
//! explicit nonces of sealed datagrams.
//!
//! Datagrams may be lost and reordered, so a receiver cannot demand nonces in order; it keeps
//! the highest nonce seen and a 64-entry bitmap of the ones just below it. A nonce is new if it
//! is above the highest, or within the window and not yet marked; anything else — a repeat, or
//! one so old that it fell out of the window — is a replay and is dropped. Only a datagram that
//! authenticated is marked ([`ReplayWindow::accept`] after the AEAD check), so a forged
//! datagram cannot burn a nonce the genuine one will need.

/// Nonces a window remembers below the highest one seen.
pub const REPLAY_WINDOW: u64 = 64;

/// The window of nonces seen. See the module docs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayWindow {
    /// The highest nonce accepted, if any.
    highest: Option<u64>,
    /// Bit i set: nonce `highest − i` was accepted (bit 0 is `highest` itself).
    seen: u64,
}

impl ReplayWindow {
    /// A window that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether `nonce` would be new (checked before opening the datagram).
    pub fn is_new(&self, nonce: u64) -> bool {
        match self.highest {
            None => true,
            Some(h) if nonce > h => true,
            Some(h) => {
                let age = h - nonce;
                age < REPLAY_WINDOW && self.seen & (1 << age) == 0
            }
        }
    }

    /// Marks `nonce` as seen (after its datagram authenticated); whether it was new.
    pub fn accept(&mut self, nonce: u64) -> bool {
        if !self.is_new(nonce) {
            return false;
        }
        match self.highest {
            Some(h) if nonce <= h => self.seen |= 1 << (h - nonce),
            Some(h) => {
                let shift = nonce - h;
                self.seen = if shift >= REPLAY_WINDOW { 0 } else { self.seen << shift };
                self.seen |= 1;
                self.highest = Some(nonce);
            }
            None => {
                self.seen = 1;
                self.highest = Some(nonce);
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeats_and_nonces_older_than_the_window_are_replays() {
        let mut w = ReplayWindow::new();
        assert!(w.accept(5));
        assert!(!w.accept(5), "a repeat");
        assert!(w.accept(3), "late but within the window");
        assert!(!w.accept(3));
        assert!(w.accept(100));
        assert!(w.accept(37), "100 − 63: the oldest the window holds");
        assert!(!w.accept(36), "fell out of the window");
        assert!(!w.accept(5), "long gone");
        assert!(w.accept(u64::MAX));
        assert!(!w.accept(u64::MAX));
        assert!(w.is_new(u64::MAX - 1) && !w.is_new(0));
    }

    #[test]
    fn checking_marks_nothing() {
        let w = ReplayWindow::new();
        assert!(w.is_new(7));
        assert!(w.is_new(7), "is_new does not consume");
    }
}
