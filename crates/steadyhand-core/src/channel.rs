//! A delayed, newest-wins sample channel in discrete time (docs/ARCHITECTURE.md, "Discrete
//! time: rules and invariants").
//!
//! A sample sent at step k with delay τ(k) becomes available from step
//! `k + ceil(τ(k)/dt)`. The receiver always holds the newest sample (highest send step) that
//! has arrived; an older sample arriving later is discarded. Before anything arrives the
//! receiver holds nothing (callers treat that as zero).
//!
//! Implementation: a sample that is sent later but arrives no later than an earlier one makes
//! the earlier one useless, so pending samples are kept as a deque with strictly increasing
//! arrival steps (a monotone queue). Send and receive are O(1) amortized and, with the buffer
//! sized by what can be in flight ([`DelayChannel::for_run`]), never allocate.

use std::collections::VecDeque;

use crate::compensator::Latest;
use crate::error::{ParamError, finite, non_negative, positive};

/// Steps a sample with delay `delay` (s) spends in a channel stepping at `dt` (s):
/// `ceil(delay/dt)`, with a 1e-9-step tolerance so that e.g. 1.0 s / 1 ms is exactly 1000.
pub fn delay_steps(delay: f64, dt: f64) -> u64 {
    let steps = (delay / dt - 1e-9).ceil();
    if steps.is_finite() && steps > 0.0 { steps as u64 } else { 0 }
}

/// [`delay_steps`] for values from outside: `delay` must be in the plausible delay range
/// ([`crate::limits::DELAY`], [0, 60] s) and `dt` in [`crate::limits::DT`], else the error
/// names the argument (a step of 0 s or a NaN delay has no step count).
pub fn checked_delay_steps(delay: f64, dt: f64) -> Result<u64, ParamError> {
    crate::limits::DELAY.check("delay", finite("delay", delay)?)?;
    crate::limits::DT.check("dt", finite("dt", dt)?)?;
    Ok(delay_steps(delay, dt))
}

#[derive(Debug, Clone, Copy)]
struct Pending<T> {
    arrival: u64,
    value: T,
}

/// One direction of the network in the simulator: τ1 (device → VE) or τ2 (VE → device).
#[derive(Debug, Clone)]
pub struct DelayChannel<T> {
    dt: f64,
    /// The last delay sent with and its step count: a constant delay is divided once.
    last_delay: (f64, u64),
    pending: VecDeque<Pending<T>>,
    current: Latest<T>,
    superseded: u64,
}

/// Samples [`DelayChannel::new`] makes room for at most up front (a 1 kHz loop's 65 s): a
/// channel for longer delays grows as samples pile up instead of reserving for them all.
const UNBOUNDED_RUN_CAPACITY: u64 = 1 << 16;

impl<T: Copy> DelayChannel<T> {
    /// A channel for steps of `dt` seconds whose delays never exceed `max_delay` seconds, for
    /// a run of unknown length (larger delays still work, at the price of a buffer
    /// reallocation; so do more than 2¹⁶ samples in flight, the most it reserves).
    pub fn new(dt: f64, max_delay: f64) -> Result<Self, ParamError> {
        Self::for_run(dt, max_delay, UNBOUNDED_RUN_CAPACITY)
    }

    /// A channel for a run of `steps` steps of `dt` seconds whose delays never exceed
    /// `max_delay` seconds. Its buffer holds what can be in flight at once: the pending
    /// samples have strictly increasing arrival steps within the next `ceil(max_delay/dt)`
    /// steps, and no more than the run sends, so it is sized by the smaller of the two and
    /// never reallocates (a 60 s delay in a 1 s run reserves 1 s of samples, not 60).
    pub fn for_run(dt: f64, max_delay: f64, steps: u64) -> Result<Self, ParamError> {
        positive("dt", dt)?;
        non_negative("max_delay", max_delay)?;
        let in_flight = delay_steps(max_delay, dt).min(steps);
        let capacity = usize::try_from(in_flight).unwrap_or(usize::MAX).saturating_add(2);
        Ok(Self {
            dt,
            last_delay: (0.0, 0),
            pending: VecDeque::with_capacity(capacity),
            current: Latest::none(),
            superseded: 0,
        })
    }

    /// Sends `value` at step `step` with delay `delay` seconds. Steps must not decrease
    /// between calls.
    pub fn send(&mut self, step: u64, delay: f64, value: T) {
        // (Bitwise: a NaN delay never matches and takes `delay_steps`'s answer.)
        if delay.to_bits() != self.last_delay.0.to_bits() {
            self.last_delay = (delay, delay_steps(delay, self.dt));
        }
        let arrival = step + self.last_delay.1;
        while self.pending.back().is_some_and(|p| p.arrival >= arrival) {
            self.pending.pop_back();
            self.superseded += 1;
        }
        self.pending.push_back(Pending { arrival, value });
    }

    /// The newest sample that has arrived by step `step`, held: what a compensator half takes.
    pub fn receive(&mut self, step: u64) -> &Latest<T> {
        while let Some(p) = self.pending.front().copied().filter(|p| p.arrival <= step) {
            self.pending.pop_front();
            self.current.arrive(p.value);
        }
        &self.current
    }

    /// Samples that were overtaken by a newer one and will never be delivered.
    pub fn superseded(&self) -> u64 {
        self.superseded
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delay_steps_rounds_up_with_tolerance() {
        assert_eq!(delay_steps(1.0, 0.001), 1000);
        assert_eq!(delay_steps(0.5, 0.001), 500);
        assert_eq!(delay_steps(0.0015, 0.001), 2);
        assert_eq!(delay_steps(0.0, 0.001), 0);
    }

    #[test]
    fn checked_delay_steps_refuses_what_has_no_step_count() {
        assert_eq!(checked_delay_steps(1.0, 1e-3), Ok(1000));
        assert_eq!(checked_delay_steps(0.0, 1e-3), Ok(0));
        let message = |d: f64, dt: f64| checked_delay_steps(d, dt).unwrap_err().to_string();
        assert_eq!(message(1.0, 0.0), "dt = 0 s is outside the plausible range [1e-6, 1] s");
        assert_eq!(message(-1.0, 1e-3), "delay = -1 s is outside the plausible range [0, 60] s");
        assert_eq!(message(f64::NAN, 1e-3), "delay must be finite (got NaN)");
    }

    #[test]
    fn the_buffer_holds_what_can_be_in_flight_not_the_whole_delay() {
        // 60 s of delay at 1 µs steps is 6·10⁷ samples; a 1000-step run sends at most 1000.
        let ch = DelayChannel::<[f64; 3]>::for_run(1e-6, 60.0, 1000).unwrap();
        assert!((1002..4096).contains(&ch.pending.capacity()), "{}", ch.pending.capacity());
        // Without a run length the reservation is bounded too.
        let ch = DelayChannel::<[f64; 3]>::new(1e-6, 60.0).unwrap();
        assert!(ch.pending.capacity() < 1 << 17, "{}", ch.pending.capacity());
        // A short delay in a long run: the delay bounds it.
        let ch = DelayChannel::<f64>::for_run(1e-3, 0.003, 1_000_000).unwrap();
        assert!(ch.pending.capacity() < 64, "{}", ch.pending.capacity());
    }

    #[test]
    fn a_full_buffer_never_reallocates_during_its_run() {
        // Delay 50 steps, run 20 steps: at most 20 samples are ever pending.
        let mut ch = DelayChannel::for_run(1.0, 50.0, 20).unwrap();
        let reserved = ch.pending.capacity();
        for k in 0..20u64 {
            ch.send(k, 50.0, k);
            assert_eq!(ch.receive(k).get(), None);
        }
        assert_eq!((ch.pending.len(), ch.pending.capacity()), (20, reserved));
    }

    #[test]
    fn constant_delay_delivers_each_sample_after_d_steps() {
        let mut ch = DelayChannel::new(0.001, 0.003).unwrap();
        let mut got = Vec::new();
        for k in 0..10u64 {
            ch.send(k, 0.003, k);
            got.push(ch.receive(k).get().copied());
        }
        assert_eq!(got[..3], [None, None, None]);
        for (k, g) in got.iter().enumerate().skip(3) {
            assert_eq!(*g, Some(k as u64 - 3));
        }
        assert_eq!(ch.superseded(), 0);
    }

    #[test]
    fn shrinking_delay_supersedes_older_samples() {
        // Sample 0 has 5 steps of delay, sample 1 only 1: sample 1 arrives first (step 2) and
        // sample 0 (due at step 5) must never replace it.
        let mut ch = DelayChannel::new(1.0, 10.0).unwrap();
        ch.send(0, 5.0, 'a');
        ch.send(1, 1.0, 'b');
        assert_eq!(ch.receive(1).get(), None);
        assert_eq!(ch.receive(2).get(), Some(&'b'));
        assert_eq!(ch.receive(6).get(), Some(&'b'));
        assert_eq!(ch.superseded(), 1);
    }

    #[test]
    fn receive_holds_the_last_sample_when_nothing_new_arrives() {
        let mut ch = DelayChannel::new(1.0, 2.0).unwrap();
        ch.send(0, 0.0, 7);
        assert_eq!(ch.receive(0).get(), Some(&7));
        assert_eq!(ch.receive(100).get(), Some(&7));
    }
}
