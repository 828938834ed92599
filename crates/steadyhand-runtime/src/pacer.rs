//! A paced loop for apps that do not have one: spin-sleep to a fixed rate, with period-error
//! statistics.
//!
//! Each tick is scheduled at `start + k·T`. The pacer sleeps until shortly before the tick
//! (the OS oversleeps by tens of µs) and spins the rest, which keeps the period error in the
//! µs range on an idle core. A tick that starts more than a whole period late is a **missed
//! deadline**. What happens next is the [`Overrun`] policy:
//! - [`Overrun::CatchUp`] (the default) runs the late ticks back to back until the schedule
//!   is met again, like a physics engine's fixed-step accumulator. A loop that integrates a
//!   model in ticks (the MMSP halves, the VE, a simulated device) must do this: skipped ticks
//!   would make its model time run slower than the peer's, and under MMSP a VE whose model
//!   x_s skipped ticks keeps a position offset against the device's x_h.
//! - [`Overrun::Skip`] drops the missed ticks and re-anchors the schedule, for loops whose
//!   ticks are idempotent samplers.
//!
//! Either way a stall longer than `max_burst` periods is not caught up beyond that.
//!
//! The pacer reads time from a [`HostClock`]: the monotonic clock by default, a manual one in
//! tests, on which it lets time pass instead of sleeping and spinning.

use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use hdrhistogram::Histogram;
use serde::Serialize;
use steadyhand_core::ParamError;
use steadyhand_transport::MonotonicClock;

use crate::clock::HostClock;

/// The slowest loop a pacer runs (Hz): one tick a second. Slower "loops" are not haptic, and
/// a period of hours would make a stop request wait that long.
pub const MIN_RATE_HZ: f64 = 1.0;
/// The fastest loop a pacer runs (Hz).
pub const MAX_RATE_HZ: f64 = 1e6;

/// How long before a tick the pacer stops sleeping and starts spinning (a normal thread: the
/// OS oversleeps by tens of µs).
pub const SPIN_WINDOW: Duration = Duration::from_micros(200);
/// The largest share of a period a real-time (SCHED_FIFO) loop spins ([`crate::Realtime`]):
/// such a thread must leave the CPU between ticks. One that spins through whole periods
/// (200 µs of spin is all of a 10 kHz period) runs into the kernel's real-time throttling
/// (`sched_rt_runtime_us`, 95 % of each second) and is stopped for tens of ms at a time
/// (docs/BENCHMARKS.md).
pub const REALTIME_SPIN_SHARE: f64 = 0.5;

/// What the pacer does after a missed deadline (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Overrun {
    /// Run the late ticks back to back, at most `max_burst` of them.
    CatchUp {
        /// Largest number of late ticks run in a burst; the rest are skipped.
        max_burst: u32,
    },
    /// Skip late ticks and re-anchor the schedule.
    Skip,
}

impl Default for Overrun {
    fn default() -> Self {
        Overrun::CatchUp { max_burst: 100 }
    }
}

/// Timing of a paced loop: `|actual period − T|` percentiles and missed deadlines.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopSummary {
    /// Ticks run.
    pub ticks: u64,
    /// Nominal rate (Hz).
    pub rate_hz: f64,
    /// Ticks that started more than a period late (run late in a catch-up burst, or
    /// skipped).
    pub missed_deadlines: u64,
    /// Of those, ticks not run at all: skipped by a paced loop to catch up, or, in a loop
    /// clocked by its peer, the peer's states its own clock's ticks stood in for.
    pub skipped_ticks: u64,
    /// Median period error (µs).
    pub period_error_p50_us: f64,
    /// 99th percentile period error (µs).
    pub period_error_p99_us: f64,
    /// 99.9th percentile period error (µs).
    pub period_error_p999_us: f64,
    /// Largest period error (µs).
    pub period_error_max_us: f64,
}

/// Schedules ticks at a fixed rate; see the module docs.
#[derive(Debug)]
pub struct Pacer<C: HostClock = MonotonicClock> {
    clock: C,
    period: Duration,
    overrun: Overrun,
    spin_window: Duration,
    /// Clock readings of tick 0, of the next tick and of the last.
    start: Duration,
    next: Duration,
    last_tick: Option<Duration>,
    ticks: u64,
    missed: u64,
    skipped: u64,
    errors: Histogram<u64>,
}

impl Pacer {
    /// A pacer at `rate_hz` (in [[`MIN_RATE_HZ`], [`MAX_RATE_HZ`]]) with the default
    /// [`Overrun`] policy.
    pub fn new(rate_hz: f64) -> Result<Self, ParamError> {
        Self::with_overrun(rate_hz, Overrun::default())
    }

    /// A pacer at `rate_hz` with the given overrun policy.
    pub fn with_overrun(rate_hz: f64, overrun: Overrun) -> Result<Self, ParamError> {
        Pacer::with_clock(rate_hz, overrun, MonotonicClock::new())
    }
}

impl<C: HostClock> Pacer<C> {
    /// A pacer at `rate_hz` with the given overrun policy on `clock` (a manual clock in a
    /// test; tick 0 is its reading now).
    pub fn with_clock(rate_hz: f64, overrun: Overrun, clock: C) -> Result<Self, ParamError> {
        if !(rate_hz.is_finite() && (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&rate_hz)) {
            return Err(ParamError::Invalid {
                field: "rate".into(),
                reason: format!("must be in [{MIN_RATE_HZ}, {MAX_RATE_HZ}] Hz (got {rate_hz})"),
            });
        }
        let now = clock.now();
        Ok(Self {
            clock,
            period: Duration::from_secs_f64(1.0 / rate_hz),
            overrun,
            spin_window: SPIN_WINDOW,
            start: now,
            next: now,
            last_tick: None,
            ticks: 0,
            missed: 0,
            skipped: 0,
            errors: Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("static bounds"),
        })
    }

    /// This pacer, spinning the last `window` before each tick instead of [`SPIN_WINDOW`]
    /// (a SCHED_FIFO loop's: [`crate::Realtime::spin_window`]).
    pub fn with_spin_window(mut self, window: Duration) -> Self {
        self.spin_window = window;
        self
    }

    /// The nominal period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// Time since tick 0 (the schedule's time base).
    pub fn elapsed(&self) -> Duration {
        self.clock.now().saturating_sub(self.start)
    }

    /// The clock it reads.
    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// Waits for the next tick and returns its scheduled time since the start.
    pub fn wait(&mut self) -> Duration {
        let clock = self.clock.clone();
        self.wait_with(|d| clock.sleep(d))
    }

    /// [`Pacer::wait`], handing the time before the spin window to `idle` instead of sleeping
    /// it: `idle(d)` must return within about `d` (a host waits on its link for datagrams
    /// there), and is called again with what is left if it returns early.
    pub fn wait_with(&mut self, mut idle: impl FnMut(Duration)) -> Duration {
        loop {
            let now = self.clock.now();
            if now >= self.next {
                break;
            }
            let left = self.next - now;
            if left > self.spin_window {
                idle(left - self.spin_window);
            } else if self.clock.is_real() {
                std::hint::spin_loop();
            } else {
                self.clock.sleep(left);
            }
        }
        let now = self.clock.now();
        let late = now - self.next;
        if late > self.period {
            self.missed += 1;
            let behind = (late.as_nanos() / self.period.as_nanos()) as u64;
            let keep = match self.overrun {
                Overrun::CatchUp { max_burst } => behind.min(u64::from(max_burst)),
                Overrun::Skip => 0,
            };
            if behind > keep {
                // Give up on the ticks beyond the burst: re-anchor that much later.
                self.skipped += behind - keep;
                self.next += self.period * (behind - keep) as u32;
            }
        }
        if let Some(prev) = self.last_tick {
            let actual = now - prev;
            let err = actual.abs_diff(self.period).as_nanos() as u64;
            self.errors.saturating_record(err.max(1));
        }
        self.last_tick = Some(now);
        let scheduled = self.next - self.start;
        self.next += self.period;
        self.ticks += 1;
        scheduled
    }

    /// The statistics so far.
    pub fn summary(&self) -> LoopSummary {
        summary_of(self.ticks, self.period, self.missed, self.skipped, &self.errors)
    }
}

/// The timing of a loop clocked by its peer ([`crate::Host::run_clocked`]) as a
/// [`LoopSummary`]: the spacing of its ticks against the nominal period, and the ticks its own
/// clock made (as missed deadlines).
#[derive(Debug)]
pub(crate) struct ClockedTiming {
    period: Duration,
    last: Option<Duration>,
    ticks: u64,
    own_clock: u64,
    /// Peer states taken in without a tick: an own-clock tick stood in for each.
    stood_in: u64,
    errors: Histogram<u64>,
}

impl ClockedTiming {
    pub(crate) fn new(period: Duration) -> Self {
        Self {
            period,
            last: None,
            ticks: 0,
            own_clock: 0,
            stood_in: 0,
            errors: Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("static bounds"),
        }
    }

    /// A tick at `now`, clocked by the peer or (not `clocked`) by the loop's own clock.
    pub(crate) fn tick(&mut self, now: Duration, clocked: bool) {
        if let Some(prev) = self.last {
            let err = (now - prev).abs_diff(self.period).as_nanos() as u64;
            self.errors.saturating_record(err.max(1));
        }
        self.last = Some(now);
        self.ticks += 1;
        self.own_clock += u64::from(!clocked);
    }

    /// A peer state that an own-clock tick already stood in for: no tick.
    pub(crate) fn skip(&mut self) {
        self.stood_in += 1;
    }

    pub(crate) fn summary(&self) -> LoopSummary {
        summary_of(self.ticks, self.period, self.own_clock, self.stood_in, &self.errors)
    }
}

/// A [`LoopSummary`] of `ticks` at `period` with these period errors (ns).
fn summary_of(
    ticks: u64,
    period: Duration,
    missed: u64,
    skipped: u64,
    errors: &Histogram<u64>,
) -> LoopSummary {
    let us = |q: f64| {
        if errors.is_empty() { 0.0 } else { errors.value_at_quantile(q) as f64 / 1e3 }
    };
    LoopSummary {
        ticks,
        rate_hz: 1.0 / period.as_secs_f64(),
        missed_deadlines: missed,
        skipped_ticks: skipped,
        period_error_p50_us: us(0.5),
        period_error_p99_us: us(0.99),
        period_error_p999_us: us(0.999),
        period_error_max_us: if errors.is_empty() { 0.0 } else { errors.max() as f64 / 1e3 },
    }
}

/// Runs `tick(now)` at `rate_hz` until it breaks, `duration` has passed, or `stop` is set.
/// `now` is the tick's scheduled time since the loop started. Overruns are caught up
/// ([`Overrun::default`]).
pub fn run(
    rate_hz: f64,
    duration: Option<Duration>,
    stop: Option<&AtomicBool>,
    tick: impl FnMut(Duration) -> ControlFlow<()>,
) -> Result<LoopSummary, ParamError> {
    Ok(run_with(Pacer::new(rate_hz)?, duration, stop, tick))
}

/// [`run`] with a pacer of the caller's (e.g. another [`Overrun`] policy, or a manual clock).
pub fn run_with<C: HostClock>(
    mut pacer: Pacer<C>,
    duration: Option<Duration>,
    stop: Option<&AtomicBool>,
    mut tick: impl FnMut(Duration) -> ControlFlow<()>,
) -> LoopSummary {
    loop {
        let now = pacer.wait();
        if duration.is_some_and(|d| now >= d) || stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            break;
        }
        if tick(now).is_break() {
            break;
        }
    }
    pacer.summary()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_the_expected_number_of_ticks_and_stops() {
        let mut seen = Vec::new();
        let s = run(1000.0, None, None, |now| {
            seen.push(now);
            if seen.len() == 50 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        })
        .unwrap();
        assert_eq!(seen.len(), 50);
        assert_eq!(s.ticks, 50);
        // Tick times are non-decreasing and the schedule advanced by about 49 periods.
        assert!(seen.windows(2).all(|w| w[1] >= w[0]));
        assert!(seen[49] >= Duration::from_millis(49) - Duration::from_micros(1));
        assert!(s.period_error_p50_us >= 0.0 && s.period_error_max_us >= s.period_error_p50_us);
    }

    fn stall_at_tick_3(pacer: Pacer) -> (LoopSummary, Vec<Duration>) {
        let mut seen = Vec::new();
        let s = run_with(pacer, None, None, |now| {
            seen.push(now);
            if seen.len() == 3 {
                std::thread::sleep(Duration::from_millis(20));
            }
            if seen.len() == 40 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        });
        (s, seen)
    }

    #[test]
    fn catch_up_runs_every_scheduled_tick_after_a_stall() {
        let (s, seen) = stall_at_tick_3(Pacer::new(1000.0).unwrap());
        assert!(s.missed_deadlines >= 15, "{s:?}");
        assert_eq!(s.skipped_ticks, 0);
        // Scheduled times advance by exactly one period per tick: nothing was skipped.
        for (k, t) in seen.iter().enumerate() {
            assert_eq!(*t, Duration::from_millis(k as u64));
        }
    }

    #[test]
    fn skip_policy_drops_the_missed_ticks() {
        let (s, seen) = stall_at_tick_3(Pacer::with_overrun(1000.0, Overrun::Skip).unwrap());
        assert!(s.skipped_ticks >= 15, "{s:?}");
        assert!(seen[3] >= Duration::from_millis(20), "the schedule jumped past the stall");
    }

    #[test]
    fn on_a_manual_clock_the_schedule_is_kept_to_the_nanosecond_and_a_stall_caught_up() {
        use steadyhand_transport::Clock;
        let clock = steadyhand_transport::ManualClock::new();
        let pacer = Pacer::with_clock(1000.0, Overrun::default(), clock.clone()).unwrap();
        let mut seen = Vec::new();
        let s = run_with(pacer, None, None, |now| {
            seen.push((now, clock.now()));
            if seen.len() == 3 {
                clock.advance(Duration::from_micros(4_500));
            }
            if seen.len() == 10 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        });
        let ms = |k: u64| Duration::from_millis(k);
        // Each tick runs at its scheduled time but those the stall made late (3 to 6, run at
        // 6.5 ms back to back), and after it on time again.
        let at: Vec<Duration> = seen.iter().map(|(_, at)| *at).collect();
        let late = Duration::from_micros(6_500);
        assert_eq!(at, [ms(0), ms(1), ms(2), late, late, late, late, ms(7), ms(8), ms(9)]);
        assert!(seen.iter().enumerate().all(|(k, (now, _))| *now == ms(k as u64)));
        // Ticks 3, 4 and 5 began more than a period late.
        assert_eq!((s.ticks, s.missed_deadlines, s.skipped_ticks), (10, 3, 0), "{s:?}");
    }

    #[test]
    fn rejects_bad_rates() {
        assert!(Pacer::new(0.0).is_err());
        assert!(Pacer::new(f64::NAN).is_err());
        assert!(Pacer::new(-5.0).is_err());
        assert!(Pacer::new(1e-12).is_err(), "a period of days would never see a stop");
    }
}
