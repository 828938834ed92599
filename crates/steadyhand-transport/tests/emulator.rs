//! Network-emulator tests on a manual clock with fixed seeds: delay distribution, loss
//! (Bernoulli and Gilbert–Elliott bursts), duplication, reordering, determinism, time-varying
//! delay, overflow and configuration errors.

use std::time::{Duration, Instant};

use steadyhand_core::delay::DelayProfile;
use steadyhand_transport::emulator::EmulatorConfigError;
use steadyhand_transport::{
    Emulated, EmulatorConfig, EmulatorStats, InProcessLink, Jitter, Link, Loss, ManualClock,
};

const MS: u64 = 1_000_000;

/// One delivery: (send index, send time ns, delivery time ns).
type Delivery = (u64, u64, u64);

fn frame(index: u64, sent_ns: u64) -> [u8; 16] {
    let mut f = [0u8; 16];
    f[..8].copy_from_slice(&index.to_le_bytes());
    f[8..].copy_from_slice(&sent_ns.to_le_bytes());
    f
}

fn word(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}

/// Sends `n` frames every `period_ns` through an emulator on a manual clock and records the
/// exact delivery time of each: the clock jumps from event to event (next send or next due
/// frame), so no delivery is quantized by a polling step.
fn run(config: EmulatorConfig, n: u64, period_ns: u64) -> (Vec<Delivery>, EmulatorStats) {
    let clock = ManualClock::new();
    let (a, mut b) = InProcessLink::pair_with_capacity(64);
    let mut emu = Emulated::with_clock(a, config, clock.clone()).unwrap();
    let mut out = Vec::new();
    let mut buf = [0u8; 64];
    let mut sent = 0;
    loop {
        let next_send = (sent < n).then_some(sent * period_ns);
        let next_due = emu.next_due().map(|d| d.as_nanos() as u64);
        let t = match (next_send, next_due) {
            (Some(s), Some(d)) => s.min(d),
            (Some(s), None) => s,
            (None, Some(d)) => d,
            (None, None) => break,
        };
        clock.set(Duration::from_nanos(t));
        if next_send == Some(t) {
            emu.send(&frame(sent, t)).unwrap();
            sent += 1;
        } else {
            emu.poll();
        }
        while let Some(len) = b.try_recv(&mut buf).unwrap() {
            assert_eq!(len, 16);
            out.push((word(&buf, 0), word(&buf, 8), t));
        }
    }
    (out, emu.emulator_stats())
}

fn constant(delay: f64) -> DelayProfile {
    DelayProfile::constant(delay).unwrap()
}

fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

fn delays_s(d: &[Delivery]) -> Vec<f64> {
    d.iter().map(|&(_, s, r)| (r - s) as f64 * 1e-9).collect()
}

fn count_reorders(d: &[Delivery]) -> u64 {
    let mut highest = None;
    let mut n = 0;
    for &(i, _, _) in d {
        match highest {
            Some(h) if i < h => n += 1,
            _ => highest = Some(i),
        }
    }
    n
}

#[test]
fn constant_delay_plus_normal_jitter_has_the_configured_mean_and_spread() {
    let (mu, sigma, n) = (0.010, 0.002, 20_000);
    let config = EmulatorConfig {
        delay: constant(mu),
        jitter: Jitter::Normal { mean: 0.0, std_dev: sigma },
        seed: 1,
        ..EmulatorConfig::default()
    };
    let (d, stats) = run(config, n, MS);
    assert_eq!(d.len() as u64, n, "nothing lost or duplicated");
    assert_eq!(stats.delivered, n);
    let (mean, std) = mean_std(&delays_s(&d));
    let se = sigma / (n as f64).sqrt();
    assert!((mean - mu).abs() < 4.0 * se, "mean {mean} vs {mu} ± {}", 4.0 * se);
    // The standard error of a sample standard deviation is about σ / √(2n) (0.5 % here).
    assert!((std / sigma - 1.0).abs() < 0.03, "std {std} vs {sigma}");
}

#[test]
fn uniform_jitter_has_the_configured_mean_and_spread() {
    let (base, low, high, n) = (0.005, 0.0, 0.004, 20_000);
    let config = EmulatorConfig {
        delay: constant(base),
        jitter: Jitter::Uniform { low, high },
        seed: 2,
        ..EmulatorConfig::default()
    };
    let (d, _) = run(config, n, MS);
    let ds = delays_s(&d);
    let (mean, std) = mean_std(&ds);
    let sigma = (high - low) / 12f64.sqrt();
    let expected = base + (low + high) / 2.0;
    assert!((mean - expected).abs() < 4.0 * sigma / (n as f64).sqrt(), "mean {mean}");
    assert!((std / sigma - 1.0).abs() < 0.03, "std {std} vs {sigma}");
    let (lo, hi) = ds.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    assert!(lo >= base + low - 1e-9 && hi <= base + high + 1e-9, "range {lo}..{hi}");
}

#[test]
fn bernoulli_loss_rate_is_within_four_sigma() {
    let (p, n) = (0.1, 20_000u64);
    let config =
        EmulatorConfig { loss: Loss::Bernoulli { p }, seed: 3, ..EmulatorConfig::default() };
    let (d, stats) = run(config, n, MS);
    let lost = n - d.len() as u64;
    assert_eq!(stats.lost, lost);
    assert_eq!(stats.sent, n);
    let expected = p * n as f64;
    let sigma = (n as f64 * p * (1.0 - p)).sqrt();
    assert!((lost as f64 - expected).abs() < 4.0 * sigma, "lost {lost}, expected {expected}");
}

#[test]
fn gilbert_elliott_bursts_last_one_over_p_bg() {
    let (p_gb, p_bg, n) = (0.01, 0.25, 100_000u64);
    let config = EmulatorConfig {
        loss: Loss::GilbertElliott { p_gb, p_bg, loss_good: 0.0, loss_bad: 1.0 },
        seed: 4,
        ..EmulatorConfig::default()
    };
    let (d, stats) = run(config, n, MS);
    let mut received = vec![false; n as usize];
    for &(i, _, _) in &d {
        received[i as usize] = true;
    }
    let mut bursts = Vec::new();
    let mut run_len = 0u64;
    for &r in &received {
        if r {
            if run_len > 0 {
                bursts.push(run_len as f64);
            }
            run_len = 0;
        } else {
            run_len += 1;
        }
    }
    let (mean_burst, _) = mean_std(&bursts);
    // Geometric bursts: mean 1/p_bg = 4, sd √(1−p_bg)/p_bg ≈ 3.5, ~1900 bursts.
    let se = ((1.0 - p_bg).sqrt() / p_bg) / (bursts.len() as f64).sqrt();
    assert!((mean_burst - 1.0 / p_bg).abs() < 4.0 * se, "mean burst {mean_burst}, se {se}");
    let rate = stats.lost as f64 / n as f64;
    let expected = p_gb / (p_gb + p_bg);
    assert!((rate / expected - 1.0).abs() < 0.2, "loss rate {rate} vs {expected}");
}

#[test]
fn duplication_rate_is_within_four_sigma() {
    let (p, n) = (0.05, 20_000u64);
    let config = EmulatorConfig { duplicate: p, seed: 5, ..EmulatorConfig::default() };
    let (d, stats) = run(config, n, MS);
    assert_eq!(d.len() as u64, n + stats.duplicated);
    let mut copies = vec![0u32; n as usize];
    for &(i, _, _) in &d {
        copies[i as usize] += 1;
    }
    assert!(copies.iter().all(|&c| c == 1 || c == 2));
    let twice = copies.iter().filter(|&&c| c == 2).count() as u64;
    assert_eq!(twice, stats.duplicated);
    let sigma = (n as f64 * p * (1.0 - p)).sqrt();
    assert!((twice as f64 - p * n as f64).abs() < 4.0 * sigma, "duplicated {twice}");
}

#[test]
fn jitter_larger_than_the_send_period_reorders() {
    let config = EmulatorConfig {
        delay: constant(0.010),
        jitter: Jitter::Uniform { low: 0.0, high: 0.005 },
        seed: 6,
        ..EmulatorConfig::default()
    };
    let (d, stats) = run(config, 2_000, MS);
    let reorders = count_reorders(&d);
    assert!(reorders > 100, "only {reorders} reordered");
    assert_eq!(stats.reordered, reorders);
}

#[test]
fn constant_and_causal_delays_never_reorder() {
    for delay in [
        constant(0.010),
        DelayProfile::Sinusoid { mean: 0.5, amplitude: 0.1, period: 2.0, phase: 0.0 },
        DelayProfile::PiecewiseLinear { points: vec![[0.0, 0.5], [1.0, 1.2], [2.0, 0.5]] },
    ] {
        assert!(delay.is_causal());
        let config = EmulatorConfig { delay: delay.clone(), seed: 7, ..EmulatorConfig::default() };
        let (d, stats) = run(config, 3_000, MS);
        assert_eq!(d.len(), 3_000);
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0), "{delay:?} reordered");
        assert_eq!(stats.reordered, 0);
    }
}

fn impaired(seed: u64) -> EmulatorConfig {
    EmulatorConfig {
        delay: constant(0.020),
        jitter: Jitter::Normal { mean: 0.0, std_dev: 0.003 },
        loss: Loss::GilbertElliott { p_gb: 0.02, p_bg: 0.3, loss_good: 0.01, loss_bad: 0.8 },
        duplicate: 0.02,
        seed,
        ..EmulatorConfig::default()
    }
}

#[test]
fn same_seed_same_deliveries_different_seed_different() {
    let (a, sa) = run(impaired(42), 5_000, MS);
    let (b, sb) = run(impaired(42), 5_000, MS);
    let (c, _) = run(impaired(43), 5_000, MS);
    assert_eq!(a, b);
    assert_eq!(sa, sb);
    assert_ne!(a, c);
}

#[test]
fn time_varying_delay_delivers_at_send_time_plus_tau_of_send_time() {
    let profile = DelayProfile::PiecewiseLinear { points: vec![[0.0, 0.010], [1.0, 0.050]] };
    let config = EmulatorConfig { delay: profile.clone(), ..EmulatorConfig::default() };
    let (d, _) = run(config, 2_000, MS);
    assert_eq!(d.len(), 2_000);
    for &(i, sent, delivered) in &d {
        let tau = profile.at(sent as f64 * 1e-9);
        let due = sent + (tau * 1e9).round() as u64;
        assert_eq!(delivered, due, "frame {i} sent at {sent} ns");
    }
}

#[test]
fn nothing_is_delivered_before_it_is_due() {
    // Polling on a coarse 1 ms grid: each frame appears at the first poll at or after its due
    // time, never earlier.
    let profile = DelayProfile::Sinusoid { mean: 0.030, amplitude: 0.010, period: 0.5, phase: 0.0 };
    let clock = ManualClock::new();
    let (a, mut b) = InProcessLink::pair();
    let config = EmulatorConfig { delay: profile.clone(), ..EmulatorConfig::default() };
    let mut emu = Emulated::with_clock(a, config, clock.clone()).unwrap();
    let mut buf = [0u8; 64];
    let mut seen = 0;
    for step in 0..1_200u64 {
        let now = step * MS;
        clock.set(Duration::from_nanos(now));
        if step < 1_000 {
            emu.send(&frame(step, now)).unwrap();
        } else {
            emu.poll();
        }
        while b.try_recv(&mut buf).unwrap().is_some() {
            let sent = word(&buf, 8);
            let due = sent + (profile.at(sent as f64 * 1e-9) * 1e9).round() as u64;
            assert!(now >= due && now < due + MS, "sent {sent} due {due} seen {now}");
            seen += 1;
        }
    }
    assert_eq!(seen, 1_000);
}

#[test]
fn a_full_emulator_drops_and_counts() {
    let clock = ManualClock::new();
    let (a, mut b) = InProcessLink::pair();
    let config = EmulatorConfig { delay: constant(1.0), capacity: 10, ..EmulatorConfig::default() };
    let mut emu = Emulated::with_clock(a, config, clock.clone()).unwrap();
    for i in 0..25 {
        emu.send(&frame(i, 0)).unwrap();
    }
    let s = emu.emulator_stats();
    assert_eq!((s.held, s.max_held, s.overflow_dropped), (10, 10, 15));
    clock.advance(Duration::from_secs(1));
    assert_eq!(emu.poll(), 10);
    let mut buf = [0u8; 64];
    let mut got = Vec::new();
    while b.try_recv(&mut buf).unwrap().is_some() {
        got.push(word(&buf, 0));
    }
    assert_eq!(got, (0..10).collect::<Vec<_>>());
    assert_eq!(emu.emulator_stats().held, 0);
    assert_eq!(emu.held(), 0);
}

#[test]
fn recv_timeout_releases_held_frames_on_the_real_clock() {
    // Ping-pong through a 20 ms emulated delay on the monotonic clock: the sender's wait in
    // recv_timeout releases its held frame when due.
    let (a, mut b) = InProcessLink::pair();
    let config = EmulatorConfig { delay: constant(0.020), ..EmulatorConfig::default() };
    let mut emu = Emulated::new(a, config).unwrap();
    let start = Instant::now();
    emu.send(b"ping").unwrap();
    assert_eq!(emu.held(), 1);
    let mut buf = [0u8; 16];
    let echo = std::thread::spawn(move || {
        let n = b.recv_timeout(&mut buf, Duration::from_secs(2)).unwrap().expect("ping");
        b.send(&buf[..n]).unwrap();
        b
    });
    let mut buf = [0u8; 16];
    let n = emu.recv_timeout(&mut buf, Duration::from_secs(2)).unwrap().expect("pong");
    let rtt = start.elapsed();
    assert_eq!(&buf[..n], b"ping");
    assert!(rtt >= Duration::from_millis(20), "{rtt:?}");
    assert!(rtt < Duration::from_secs(1), "{rtt:?}");
    drop(echo.join().unwrap());
}

#[test]
fn recv_timeout_on_a_stopped_manual_clock_still_returns() {
    let (a, _b) = InProcessLink::pair();
    let config = EmulatorConfig { delay: constant(10.0), ..EmulatorConfig::default() };
    let mut emu = Emulated::with_clock(a, config, ManualClock::new()).unwrap();
    emu.send(b"held").unwrap();
    // The held frame is never due on a clock that does not move; the wait must still end.
    let got = returns_within(Duration::from_secs(5), move || {
        let mut buf = [0u8; 16];
        emu.recv_timeout(&mut buf, Duration::from_millis(30)).unwrap()
    });
    assert_eq!(got, None);
}

/// Runs `f` on its own thread and returns its result, failing the test if it has not returned
/// within `limit` (a hang, not a speed: the limit is far above any real duration).
fn returns_within<T: Send + 'static>(limit: Duration, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(limit).expect("the call hung")
}

#[test]
fn invalid_configurations_are_rejected() {
    let ok = EmulatorConfig::default();
    ok.validate().unwrap();
    let cases: Vec<(EmulatorConfig, &str)> = vec![
        (EmulatorConfig { loss: Loss::Bernoulli { p: 1.5 }, ..ok.clone() }, "loss.p"),
        (EmulatorConfig { loss: Loss::Bernoulli { p: f64::NAN }, ..ok.clone() }, "loss.p"),
        (
            EmulatorConfig {
                loss: Loss::GilbertElliott { p_gb: 0.1, p_bg: -0.1, loss_good: 0.0, loss_bad: 1.0 },
                ..ok.clone()
            },
            "loss.p_bg",
        ),
        (EmulatorConfig { duplicate: 2.0, ..ok.clone() }, "duplicate"),
        (EmulatorConfig { jitter: Jitter::Uniform { low: 0.2, high: 0.1 }, ..ok.clone() }, "low"),
        (
            EmulatorConfig { jitter: Jitter::Normal { mean: 0.0, std_dev: -1.0 }, ..ok.clone() },
            "std_dev",
        ),
        (
            EmulatorConfig {
                jitter: Jitter::Normal { mean: f64::INFINITY, std_dev: 1.0 },
                ..ok.clone()
            },
            "mean",
        ),
        (EmulatorConfig { capacity: 0, ..ok.clone() }, "capacity"),
        (EmulatorConfig { delay: DelayProfile::Constant { delay: -1.0 }, ..ok.clone() }, "delay"),
    ];
    for (config, field) in cases {
        let err = config.validate().unwrap_err();
        assert!(err.to_string().contains(field), "{err} should name {field}");
        let (a, _b) = InProcessLink::pair();
        assert!(Emulated::new(a, config).is_err());
    }
    assert!(matches!(
        EmulatorConfig { capacity: 0, ..ok }.validate(),
        Err(EmulatorConfigError::ZeroCapacity)
    ));
}

#[test]
fn a_live_node_s_emulator_takes_delays_up_to_a_minute() {
    use steadyhand_transport::emulator::MAX_LIVE_DELAY;
    let live = |delay: f64| {
        EmulatorConfig::live(DelayProfile::constant(delay).expect("a delay"), 0.0, 0.0, 1)
    };
    assert!(live(MAX_LIVE_DELAY).is_ok(), "the upper end is included");
    let err = live(1e300).unwrap_err().to_string();
    assert_eq!(
        err,
        "emulator delay: a one-way delay of up to 1e300 s; a live node's is at most 60 s"
    );
    assert!(live(60.001).is_err());
}

/// A link whose sends fail with the errors it is given, in turn.
struct Refusing(Vec<steadyhand_transport::LinkError>);

impl Link for Refusing {
    fn send(&mut self, _frame: &[u8]) -> Result<(), steadyhand_transport::LinkError> {
        match self.0.pop() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
    fn try_recv(
        &mut self,
        _buf: &mut [u8],
    ) -> Result<Option<usize>, steadyhand_transport::LinkError> {
        Ok(None)
    }
    fn recv_timeout(
        &mut self,
        _buf: &mut [u8],
        _timeout: Duration,
    ) -> Result<Option<usize>, steadyhand_transport::LinkError> {
        Ok(None)
    }
    fn stats(&self) -> steadyhand_transport::LinkStats {
        steadyhand_transport::LinkStats::default()
    }
}

#[test]
fn a_held_frame_the_link_refuses_for_good_fails_the_next_send_and_transient_ones_do_not() {
    use std::io::{Error, ErrorKind};
    use steadyhand_transport::LinkError;
    let clock = ManualClock::new();
    let config = EmulatorConfig { delay: constant(0.010), ..EmulatorConfig::default() };
    // Popped from the back: would-block, then connection refused, then permission denied.
    let errors = vec![
        LinkError::Io(Error::from(ErrorKind::PermissionDenied)),
        LinkError::Io(Error::from(ErrorKind::ConnectionRefused)),
        LinkError::WouldBlock,
    ];
    let mut emu = Emulated::with_clock(Refusing(errors), config, clock.clone()).unwrap();
    emu.send(b"one").unwrap();
    emu.send(b"two").unwrap();
    emu.send(b"three").unwrap();
    // All three fall due together: would-block and refused are only counted, the permission
    // error comes back from the next send (once), which still takes its frame in.
    clock.set(Duration::from_millis(10));
    let err = emu.send(b"four").unwrap_err();
    assert!(matches!(&err, LinkError::Io(e) if e.kind() == ErrorKind::PermissionDenied), "{err:?}");
    assert_eq!(emu.emulator_stats().inner_send_errors, 3);
    assert_eq!(emu.held(), 1);
    clock.set(Duration::from_millis(20));
    emu.send(b"five").unwrap();
    assert_eq!(emu.emulator_stats().delivered, 1);
}
