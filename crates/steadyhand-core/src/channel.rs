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
//! sized from the profile's largest delay, never allocate.

use std::collections::VecDeque;

use crate::compensator::Latest;
use crate::error::{ParamError, non_negative, positive};

/// Steps a sample with delay `delay` (s) spends in a channel stepping at `dt` (s):
/// `ceil(delay/dt)`, with a 1e-9-step tolerance so that e.g. 1.0 s / 1 ms is exactly 1000.
pub fn delay_steps(delay: f64, dt: f64) -> u64 {
    let steps = (delay / dt - 1e-9).ceil();
    if steps.is_finite() && steps > 0.0 { steps as u64 } else { 0 }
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
    pending: VecDeque<Pending<T>>,
    current: Latest<T>,
    superseded: u64,
}

impl<T: Copy> DelayChannel<T> {
    /// A channel for steps of `dt` seconds whose delays never exceed `max_delay` seconds
    /// (larger delays still work, at the price of a buffer reallocation).
    pub fn new(dt: f64, max_delay: f64) -> Result<Self, ParamError> {
        positive("dt", dt)?;
        non_negative("max_delay", max_delay)?;
        let capacity = delay_steps(max_delay, dt) as usize + 2;
        Ok(Self {
            dt,
            pending: VecDeque::with_capacity(capacity),
            current: Latest::none(),
            superseded: 0,
        })
    }

    /// Sends `value` at step `step` with delay `delay` seconds. Steps must not decrease
    /// between calls.
    pub fn send(&mut self, step: u64, delay: f64, value: T) {
        let arrival = step + delay_steps(delay, self.dt);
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
