//! `PeerClock`: when a loop clocked by its peer's state packets ticks ([`Host::run_clocked`],
//! `serve --clock device`), as a plain state machine on explicit instants (node time): the
//! host tells it each state that arrived and each deadline that passed without one, and it
//! says whether to tick, to answer without a tick, or to go on waiting.
//!
//! **The device-clocked loop's rule** (the one place it is written; docs link here). Two
//! free-running loops make every answer wait for the device's next tick, so a VE of one user
//! may instead step on each state packet its device sends and answer at once: the answer
//! comes within the device's tick and the VE steps exactly as often as the device. Each new
//! peer state is answered by a tick of its own; after [`CLOCK_FALLBACK`] periods without one
//! the loop ticks on its own clock, and every period after that, so a lost packet does not
//! stall the world. Those own ticks stand in for the peer's: the states that come after them
//! (a peer that stalled catches up in a burst) are taken in without a tick, as many as the own
//! clock made, so the loop steps once per peer tick in all. The peer's ticks are counted by
//! its sequence numbers (accepted + skipped), so a state lost on the way is not made up
//! twice; more than [`CLOCK_CATCH_UP`] own ticks in a row are a gap, not a stall, and are not
//! made up. A state taken in without a tick is still answered, with the last tick's force
//! again ([`crate::Node::repeat_reply`]; the world has not moved since), so a device that
//! waits for each answer before its next state (a lock-step driver) is never left waiting
//! for the own clock. A shared VE keeps its own clock: one device cannot set the pace of the
//! others' world.
//!
//! [`Host::run_clocked`]: crate::Host::run_clocked

use std::time::Duration;

use crate::pacer::{ClockedTiming, LoopSummary};

/// How many periods a device-clocked loop waits for the peer's next state packet before it
/// ticks on its own clock.
pub const CLOCK_FALLBACK: f64 = 1.5;

/// The most ticks a device-clocked loop's own clock makes for a silent peer that the peer's
/// next states still make up (100 ms at 1 kHz); a longer silence is a gap in the session.
pub const CLOCK_CATCH_UP: u64 = 100;

/// What the loop does next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Next {
    /// Tick now: for a new peer state, or on the own clock for a silent peer.
    Tick,
    /// A new peer state that an own tick already stood in for: answer it without a tick.
    Answer,
    /// Nothing new (a datagram that carried no new state): go on waiting.
    Wait,
}

/// When a peer-clocked loop ticks; see the module docs.
#[derive(Debug)]
pub(crate) struct PeerClock {
    period: Duration,
    timing: ClockedTiming,
    /// The last tick, or the last state answered without one.
    last: Duration,
    /// Whether `last` was the peer's (the own clock then waits [`CLOCK_FALLBACK`] periods,
    /// not one).
    after_peer: bool,
    /// The peer's ticks when the loop started, and as last seen.
    first: u64,
    seen: u64,
    /// Own ticks since the peer's first state that no state of the peer has matched yet.
    ahead: u64,
}

impl PeerClock {
    /// A loop starting at `now` with a period of `period`, the peer's ticks counted
    /// `peer_ticks` so far.
    pub(crate) fn new(period: Duration, now: Duration, peer_ticks: u64) -> Self {
        Self {
            period,
            timing: ClockedTiming::new(period),
            last: now,
            after_peer: true,
            first: peer_ticks,
            seen: peer_ticks,
            ahead: 0,
        }
    }

    /// When the next state is due: a period after the last tick.
    pub(crate) fn expected(&self) -> Duration {
        self.last + self.period
    }

    /// When the own clock ticks if no new state has come: [`CLOCK_FALLBACK`] periods after the
    /// peer's last tick, a period after an own one.
    pub(crate) fn deadline(&self) -> Duration {
        if self.after_peer {
            self.last + self.period.mul_f64(CLOCK_FALLBACK)
        } else {
            self.expected()
        }
    }

    /// A datagram came at `now`, after which the peer's ticks count `peer_ticks`.
    pub(crate) fn on_datagram(&mut self, now: Duration, peer_ticks: u64) -> Next {
        if peer_ticks <= self.seen {
            return Next::Wait;
        }
        let new = peer_ticks - self.seen;
        self.seen = peer_ticks;
        (self.last, self.after_peer) = (now, true);
        if self.ahead > CLOCK_CATCH_UP {
            self.ahead = 0;
        }
        if self.ahead >= new {
            self.ahead -= new;
            self.timing.skip();
            Next::Answer
        } else {
            self.ahead = 0;
            self.timing.tick(now, true);
            Next::Tick
        }
    }

    /// The deadline passed at `now` without a new state: an own tick.
    pub(crate) fn on_silence(&mut self, now: Duration) -> Next {
        // Before the peer's first state there is nothing for the peer to make up.
        self.ahead += u64::from(self.seen > self.first);
        self.timing.tick(now, false);
        (self.last, self.after_peer) = (now, false);
        Next::Tick
    }

    /// The loop's timing: its ticks' spacing against the period, the own ticks as missed
    /// deadlines, the states answered without a tick as skipped ticks.
    pub(crate) fn summary(&self) -> LoopSummary {
        self.timing.summary()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: Duration = Duration::from_millis(1);

    /// Runs `events` (`Some(peer_ticks)`: a datagram, `None`: the deadline passed) at their
    /// own instants, one period apart; what the clock said to each.
    fn run(clock: &mut PeerClock, t0: Duration, events: &[Option<u64>]) -> Vec<Next> {
        let mut at = t0;
        events
            .iter()
            .map(|e| {
                at += P;
                match e {
                    Some(ticks) => clock.on_datagram(at, *ticks),
                    None => clock.on_silence(at),
                }
            })
            .collect()
    }

    #[test]
    fn each_new_state_is_a_tick_and_a_datagram_without_one_is_not() {
        let t0 = Duration::from_secs(3);
        let mut clock = PeerClock::new(P, t0, 0);
        let next = run(&mut clock, t0, &[Some(1), Some(2), Some(2), Some(3)]);
        assert_eq!(next, [Next::Tick, Next::Tick, Next::Wait, Next::Tick]);
        let s = clock.summary();
        assert_eq!((s.ticks, s.missed_deadlines, s.skipped_ticks), (3, 0, 0));
    }

    #[test]
    fn the_own_clock_waits_one_and_a_half_periods_after_a_state_and_one_after_its_own_tick() {
        let t0 = Duration::from_secs(3);
        let mut clock = PeerClock::new(P, t0, 0);
        assert_eq!(clock.deadline(), t0 + P.mul_f64(CLOCK_FALLBACK));
        assert_eq!(clock.on_datagram(t0 + P, 1), Next::Tick);
        assert_eq!(clock.expected(), t0 + 2 * P);
        assert_eq!(clock.deadline(), t0 + P + P.mul_f64(CLOCK_FALLBACK));
        let silent = clock.deadline();
        assert_eq!(clock.on_silence(silent), Next::Tick);
        assert_eq!(clock.deadline(), silent + P);
    }

    #[test]
    fn states_after_a_stall_are_answered_without_ticks_as_many_as_the_own_clock_made() {
        let t0 = Duration::from_secs(3);
        let mut clock = PeerClock::new(P, t0, 0);
        // Two states, three own ticks, then the peer's burst of three and two more.
        let events = [Some(1), Some(2), None, None, None, Some(3), Some(4), Some(5), Some(6)];
        let next = run(&mut clock, t0, &events);
        use Next::*;
        assert_eq!(next, [Tick, Tick, Tick, Tick, Tick, Answer, Answer, Answer, Tick]);
        // Six peer ticks, six loop ticks.
        let s = clock.summary();
        assert_eq!((s.ticks, s.missed_deadlines, s.skipped_ticks), (6, 3, 3));
        // The state after an answer is due a period on, the own clock 1.5 periods on.
        assert_eq!(clock.deadline(), t0 + 9 * P + P.mul_f64(CLOCK_FALLBACK));
    }

    #[test]
    fn a_state_lost_on_the_way_is_not_made_up_twice() {
        let t0 = Duration::from_secs(3);
        let mut clock = PeerClock::new(P, t0, 0);
        // One own tick for state 2, which was lost: state 3 comes, its sequence number says
        // two peer ticks (2 and 3) since the last, one of them stood in for.
        let next = run(&mut clock, t0, &[Some(1), None, Some(3), Some(4)]);
        assert_eq!(next, [Next::Tick, Next::Tick, Next::Tick, Next::Tick]);
        assert_eq!(clock.summary().skipped_ticks, 0);
    }

    #[test]
    fn a_silence_longer_than_the_catch_up_is_a_gap_and_not_made_up() {
        let t0 = Duration::from_secs(3);
        let mut clock = PeerClock::new(P, t0, 0);
        let mut events = vec![Some(1)];
        events.extend(std::iter::repeat_n(None, CLOCK_CATCH_UP as usize + 1));
        events.push(Some(2));
        let next = run(&mut clock, t0, &events);
        assert_eq!(next.last(), Some(&Next::Tick), "the state after a gap is answered by a tick");
        assert_eq!(clock.summary().skipped_ticks, 0);
    }

    #[test]
    fn own_ticks_before_the_peer_s_first_state_are_not_made_up() {
        let t0 = Duration::from_secs(3);
        let mut clock = PeerClock::new(P, t0, 0);
        let next = run(&mut clock, t0, &[None, None, Some(1), Some(2)]);
        assert_eq!(next, [Next::Tick; 4]);
        assert_eq!(clock.summary().skipped_ticks, 0);
    }
}
