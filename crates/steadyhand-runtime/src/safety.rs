//! Device-side safety: every force that leaves the runtime is finite and within the device's
//! limit, and a silent link fades the force out instead of freezing or stepping it.

use std::time::Duration;

use steadyhand_core::{ParamError, Vector};

/// Clamps commanded forces to a norm limit and replaces non-finite ones with zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceLimiter {
    max_force: f64,
    /// Commands whose norm exceeded the limit and were scaled down.
    pub clamped: u64,
    /// Commands with a NaN or infinite component, replaced by zero.
    pub non_finite: u64,
}

impl ForceLimiter {
    /// A limiter for forces of norm at most `max_force` (N); a non-finite or negative limit
    /// is treated as 0, i.e. no force at all.
    pub fn new(max_force: f64) -> Self {
        let max_force = if max_force.is_finite() && max_force > 0.0 { max_force } else { 0.0 };
        Self { max_force, clamped: 0, non_finite: 0 }
    }

    /// The force to actually command for the request `f`.
    pub fn limit<const N: usize>(&mut self, f: &Vector<N>) -> Vector<N> {
        if !f.iter().all(|c| c.is_finite()) {
            self.non_finite += 1;
            return Vector::zeros();
        }
        let norm = f.norm();
        if norm > self.max_force {
            self.clamped += 1;
            // `norm` may overflow to +inf for huge finite components: scale per component then.
            return if norm.is_finite() {
                f * (self.max_force / norm)
            } else {
                let big = f.amax();
                let unit = f / big;
                unit * (self.max_force / unit.norm())
            };
        }
        *f
    }

    /// The limit (N).
    pub fn max_force(&self) -> f64 {
        self.max_force
    }
}

/// Watchdog timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WatchdogConfig {
    /// Silence after which the link counts as lost.
    pub timeout: Duration,
    /// Time the force gain takes to go from 1 to 0 (and back up on recovery).
    pub ramp: Duration,
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        Self { timeout: Duration::from_millis(100), ramp: Duration::from_millis(200) }
    }
}

impl WatchdogConfig {
    /// The shortest timeout: one tick of a 1 kHz loop. A zero timeout would call the link
    /// lost between any two packets, and fade the force out for good.
    pub const MIN_TIMEOUT: Duration = Duration::from_millis(1);
    /// The longest timeout, and the longest ramp: a minute. Longer, a device would go on
    /// pushing with the last force long after its VE went silent.
    pub const MAX_TIMEOUT: Duration = Duration::from_secs(60);
    /// The longest ramp ([`WatchdogConfig::MAX_TIMEOUT`]'s reason); 0 is a step.
    pub const MAX_RAMP: Duration = Self::MAX_TIMEOUT;

    /// Checks the timeout is in [`WatchdogConfig::MIN_TIMEOUT`, `MAX_TIMEOUT`] and the ramp
    /// at most [`WatchdogConfig::MAX_RAMP`].
    pub fn validate(&self) -> Result<(), ParamError> {
        let range = |field: &str, value: Duration, (lo, hi): (Duration, Duration)| {
            if value < lo || value > hi {
                return Err(ParamError::Invalid {
                    field: field.into(),
                    reason: format!(
                        "must be in [{} ms, {} s] (got {} s)",
                        lo.as_millis(),
                        hi.as_secs(),
                        value.as_secs_f64()
                    ),
                });
            }
            Ok(())
        };
        range("watchdog.timeout", self.timeout, (Self::MIN_TIMEOUT, Self::MAX_TIMEOUT))?;
        range("watchdog.ramp", self.ramp, (Duration::ZERO, Self::MAX_RAMP))
    }
}

/// The link as the watchdog sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkState {
    /// Nothing heard from the peer yet.
    Waiting,
    /// Packets arriving.
    Connected,
    /// Silent for longer than the timeout.
    Lost,
}

impl LinkState {
    /// Its name in recordings, reports and Python: `waiting`, `connected`, `lost`.
    pub fn as_str(self) -> &'static str {
        match self {
            LinkState::Waiting => "waiting",
            LinkState::Connected => "connected",
            LinkState::Lost => "lost",
        }
    }

    /// Its number in recordings and CSV traces: 0 waiting, 1 connected, 2 lost.
    pub fn code(self) -> u8 {
        match self {
            LinkState::Waiting => 0,
            LinkState::Connected => 1,
            LinkState::Lost => 2,
        }
    }
}

impl std::fmt::Display for LinkState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A state change, reported once when it happens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkEvent {
    /// When (node time).
    pub at: Duration,
    /// The state before.
    pub from: LinkState,
    /// The state now.
    pub to: LinkState,
}

/// Link watchdog with a force-gain ramp.
///
/// The gain multiplies the feedback force. It rises to 1 while packets arrive and falls to 0
/// when the peer has been silent for `timeout`, always linearly over `ramp`, never in a
/// step: after the last packet the force reaches zero by `timeout + ramp` at the latest.
#[derive(Debug, Clone)]
pub struct Watchdog {
    config: WatchdogConfig,
    state: LinkState,
    last_heard: Option<Duration>,
    last_update: Option<Duration>,
    gain: f64,
    events: u64,
}

impl Watchdog {
    /// A watchdog in the `Waiting` state with gain 0.
    pub fn new(config: WatchdogConfig) -> Self {
        Self {
            config,
            state: LinkState::Waiting,
            last_heard: None,
            last_update: None,
            gain: 0.0,
            events: 0,
        }
    }

    /// Notes that a valid packet from the peer arrived at `now`.
    pub fn heard(&mut self, now: Duration) {
        self.last_heard = Some(now);
    }

    /// Forgets the peer at once (it said Bye): the state becomes `Lost` on the next update.
    pub fn peer_left(&mut self) {
        self.last_heard = None;
    }

    /// Advances to `now`; returns the gain to apply and the state change, if one happened.
    pub fn update(&mut self, now: Duration) -> (f64, Option<LinkEvent>) {
        let alive = self.last_heard.is_some_and(|t| now.saturating_sub(t) <= self.config.timeout);
        let next = match (self.state, alive) {
            (_, true) => LinkState::Connected,
            (LinkState::Waiting, false) => LinkState::Waiting,
            (_, false) => LinkState::Lost,
        };
        let event =
            (next != self.state).then_some(LinkEvent { at: now, from: self.state, to: next });
        if event.is_some() {
            self.events += 1;
        }
        self.state = next;
        let elapsed = self.last_update.map_or(Duration::ZERO, |t| now.saturating_sub(t));
        self.last_update = Some(now);
        let step = if self.config.ramp.is_zero() {
            1.0
        } else {
            elapsed.as_secs_f64() / self.config.ramp.as_secs_f64()
        };
        self.gain = if next == LinkState::Connected {
            (self.gain + step).min(1.0)
        } else {
            (self.gain - step).max(0.0)
        };
        (self.gain, event)
    }

    /// The current state.
    pub fn state(&self) -> LinkState {
        self.state
    }

    /// The current gain in [0, 1].
    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// State changes so far.
    pub fn events(&self) -> u64 {
        self.events
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn limiter_clamps_norm_and_zeroes_non_finite() {
        let mut l = ForceLimiter::new(5.0);
        let f = l.limit(&Vector::<3>::new(3.0, 4.0, 12.0));
        assert!((f.norm() - 5.0).abs() < 1e-12);
        assert!((f[2] / f[0] - 4.0).abs() < 1e-12, "direction kept");
        assert_eq!(l.limit(&Vector::<1>::new(f64::NAN)), Vector::<1>::zeros());
        let huge = l.limit(&Vector::<2>::new(f64::MAX, -f64::MAX));
        assert!(huge.iter().all(|c| c.is_finite()) && (huge.norm() - 5.0).abs() < 1e-9);
        assert_eq!(l.limit(&Vector::<1>::new(2.0)), Vector::<1>::new(2.0));
        assert_eq!((l.clamped, l.non_finite), (2, 1));
    }

    #[test]
    fn watchdog_timings_outside_their_ranges_are_refused_naming_the_field() {
        let ok = WatchdogConfig::default();
        assert!(ok.validate().is_ok());
        let zero = WatchdogConfig { timeout: Duration::ZERO, ..ok };
        let err = zero.validate().unwrap_err().to_string();
        assert_eq!(err, "watchdog.timeout: must be in [1 ms, 60 s] (got 0 s)");
        let long = WatchdogConfig { ramp: Duration::from_secs(61), ..ok };
        let err = long.validate().unwrap_err().to_string();
        assert_eq!(err, "watchdog.ramp: must be in [0 ms, 60 s] (got 61 s)");
        let step = WatchdogConfig { ramp: Duration::ZERO, ..ok };
        assert!(step.validate().is_ok(), "a zero ramp is a step, allowed");
    }

    #[test]
    fn gain_ramps_up_on_contact_and_down_after_timeout_never_stepping() {
        let cfg = WatchdogConfig { timeout: ms(100), ramp: ms(200) };
        let mut w = Watchdog::new(cfg);
        assert_eq!(w.update(ms(0)).0, 0.0);
        let mut last = 0.0;
        let mut lost_at = None;
        for t in 1..=1000u64 {
            if t <= 400 {
                w.heard(ms(t));
            }
            let (g, ev) = w.update(ms(t));
            assert!((g - last).abs() <= 1.0 / 200.0 + 1e-12, "step in gain at {t} ms");
            if ev.is_some_and(|e| e.to == LinkState::Lost) {
                lost_at = Some(t);
            }
            if t == 300 {
                assert_eq!(g, 1.0);
            }
            last = g;
        }
        let lost_at = lost_at.expect("link must be declared lost");
        assert_eq!(lost_at, 501, "lost right after 100 ms of silence");
        assert_eq!(w.gain(), 0.0);
        assert_eq!(w.state(), LinkState::Lost);
        // Recovery ramps up again.
        w.heard(ms(1001));
        let (g, ev) = w.update(ms(1001));
        assert_eq!(ev.map(|e| e.to), Some(LinkState::Connected));
        assert!(g > 0.0 && g < 0.01);
    }
}
