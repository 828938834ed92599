//! The receiving policy for loop state: newest wins.
//!
//! A receiver uses the newest sample that has arrived (docs/ARCHITECTURE.md, "Discrete time:
//! rules and invariants"), so a sequence number is accepted only if it is strictly greater
//! than the last accepted one. An equal
//! number is a duplicate; a smaller one is stale (a late, reordered arrival, or a duplicate of
//! an older frame, which cannot be told apart without keeping history). Both are dropped and
//! counted separately.
//!
//! A number more than [`MAX_SEQUENCE_JUMP`] beyond the newest accepted one (before any, beyond
//! 0: a session numbers its state packets from 1) is dropped too, as **too far**: no genuine
//! sender skips a million packets, and taking such a number as the newest would make every
//! genuine packet after it stale — one forged datagram with sequence 2⁶⁴ − 1 would end the
//! session's stream.

/// How far beyond the newest accepted sequence number (or 0) a packet may jump: 2²⁰, over 17
/// minutes of packets lost in a row at 1 kHz, which the link watchdog ends long before.
pub const MAX_SEQUENCE_JUMP: u64 = 1 << 20;

/// What [`NewestWins::offer`] decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// Newer than anything before: use it.
    Accepted,
    /// Older than the last accepted packet: drop it.
    Stale,
    /// The same sequence number as the last accepted packet: drop it.
    Duplicate,
    /// More than [`MAX_SEQUENCE_JUMP`] beyond the newest: forged or corrupt, drop it.
    TooFar,
}

/// Counters of a [`NewestWins`] filter.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NewestWinsStats {
    /// Packets accepted.
    pub accepted: u64,
    /// Packets dropped as older than the last accepted.
    pub stale: u64,
    /// Packets dropped as repeats of the last accepted.
    pub duplicate: u64,
    /// Packets dropped as more than [`MAX_SEQUENCE_JUMP`] beyond the newest.
    pub too_far: u64,
    /// Sequence numbers an accepted packet jumped over: packets lost on the way, overwritten
    /// in a full receive buffer, or arriving after a newer one (then counted stale too). Not
    /// counted before the first accepted packet, nor across a [`NewestWins::reset`].
    pub skipped: u64,
}

impl std::ops::Add for NewestWinsStats {
    type Output = Self;

    /// The counters of two filters together (an inbox's two state kinds).
    fn add(self, other: Self) -> Self {
        Self {
            accepted: self.accepted + other.accepted,
            stale: self.stale + other.stale,
            duplicate: self.duplicate + other.duplicate,
            too_far: self.too_far + other.too_far,
            skipped: self.skipped + other.skipped,
        }
    }
}

/// Accepts strictly increasing sequence numbers only.
#[derive(Debug, Clone, Default)]
pub struct NewestWins {
    last: Option<u64>,
    stats: NewestWinsStats,
}

impl NewestWins {
    /// A filter that has accepted nothing yet (the first offer is always accepted).
    pub fn new() -> Self {
        Self::default()
    }

    /// Judges `sequence` and, if accepted, remembers it as the newest.
    pub fn offer(&mut self, sequence: u64) -> Arrival {
        match self.last {
            Some(last) if sequence == last => {
                self.stats.duplicate += 1;
                Arrival::Duplicate
            }
            Some(last) if sequence < last => {
                self.stats.stale += 1;
                Arrival::Stale
            }
            last if sequence - last.unwrap_or(0) > MAX_SEQUENCE_JUMP => {
                self.stats.too_far += 1;
                Arrival::TooFar
            }
            last => {
                self.stats.skipped += last.map_or(0, |last| sequence - last - 1);
                self.last = Some(sequence);
                self.stats.accepted += 1;
                Arrival::Accepted
            }
        }
    }

    /// The last accepted sequence number.
    pub fn last_accepted(&self) -> Option<u64> {
        self.last
    }

    /// Forgets the last accepted number (the peer restarted its numbering); keeps counters.
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// The counters.
    pub fn stats(&self) -> NewestWinsStats {
        self.stats
    }
}
