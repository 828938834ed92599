//! Range checks of every numeric command-line option, as clap value parsers.
//!
//! Each option's allowed range is a named constant below, documented once; the parser of an
//! option rejects anything outside it (NaN and infinities included) with a message naming the
//! range, which clap prints as one line, `error: invalid value '1e300' for '--duration <S>':
//! must be in (0, 31536000] s`, exiting with status 2. The ranges are what the rest of the
//! program can honour, not physical truths: a rate the pacer can keep, durations a
//! `std::time::Duration` and the trace can hold, delays the emulator's slots can hold at the
//! default rate.

use steadyhand::runtime::WatchdogConfig;

/// `--rate` (Hz) of `serve`, `device` and `demo`: the pacer spins to within µs, so 100 kHz is
/// the most a loop can mean; below 1 Hz a tick would outlast any interactive session and a
/// signal would wait a whole period to be seen.
pub const RATE_HZ: (f64, f64) = (1.0, 100_000.0);

/// `--duration` (s) of `serve` and `device`: positive (a run of no ticks reports on nothing),
/// up to a year (the trace is streamed to its file
/// and the recording flushed every second, so nothing grows with the duration in memory).
pub const LIVE_DURATION_S: (f64, f64) = (0.0, 365.0 * 86_400.0);

/// `--duration` (s) of `demo`: positive, up to an hour (its `serve` child runs 30 s longer).
pub const DEMO_DURATION_S: (f64, f64) = (0.0, 3_600.0);

/// `--duration` (s) of `sim` and `compare`: positive, up to an hour of simulated time (the
/// whole trace is kept in memory: an hour at 1 kHz is 3.6 million steps).
pub const SIM_DURATION_S: (f64, f64) = (0.0, 3_600.0);

/// `device --wait-for-peer` (s): up to a day.
pub const WAIT_FOR_PEER_S: (f64, f64) = (0.0, 86_400.0);

/// `--delay` (s) of `serve`, `device` and `demo`, one direction: up to a minute, which at the
/// default 1 kHz the emulator's 65 536 slots hold (a longer delay would overflow them).
pub const ONE_WAY_DELAY_S: (f64, f64) = (0.0, steadyhand::transport::emulator::MAX_LIVE_DELAY);

/// `--delay-estimate` of `sim`/`compare`/`margins` and `margins --delay` (s): a round trip
/// τ1 + τ2, so two one-way delays.
pub const ROUND_TRIP_S: (f64, f64) = (0.0, 2.0 * ONE_WAY_DELAY_S.1);

/// `--jitter` (s): the extra delay is uniform in [0, J]; more than 10 s is not jitter.
pub const JITTER_S: (f64, f64) = (0.0, steadyhand::transport::emulator::MAX_LIVE_JITTER);

/// `--loss`: a probability.
pub const LOSS: (f64, f64) = (0.0, 1.0);

/// `device --max-force` (N): the runtime's `device::MAX_FORCE` (positive, at most 1000 N;
/// haptic devices render tens of newtons), which the Python nodes hold to as well.
pub const MAX_FORCE_N: (f64, f64) =
    (steadyhand::runtime::device::MAX_FORCE.min, steadyhand::runtime::device::MAX_FORCE.max);

/// `device --watchdog-timeout-ms` (ms): `WatchdogConfig::MIN_TIMEOUT` (1 ms of silence) to
/// `MAX_TIMEOUT` (a minute), as `WatchdogConfig::validate` holds every node to.
pub const WATCHDOG_TIMEOUT_MS: (u64, u64) = (
    WatchdogConfig::MIN_TIMEOUT.as_millis() as u64,
    WatchdogConfig::MAX_TIMEOUT.as_millis() as u64,
);

/// `device --watchdog-ramp-ms` (ms): 0 (a step) to `WatchdogConfig::MAX_RAMP` (a minute).
pub const WATCHDOG_RAMP_MS: (u64, u64) = (0, WatchdogConfig::MAX_RAMP.as_millis() as u64);

/// `--seed`: up to 2⁵³ − 1, so the seed recorded in JSON metadata reads back exactly in any
/// JSON reader, and the demo's `seed + 1` for its VE cannot overflow.
pub const SEED: (u64, u64) = (0, (1 << 53) - 1);

/// `margins --order`: the core's delay approximations accept orders 1 to 16.
pub const ORDER: (usize, usize) = (1, 16);

/// LOW and HIGH of `margins --mass-ratios` / `--friction-ratios` (model over true value): the
/// core's `analysis::MODEL_RATIO`, which every stability map holds its ratios to.
pub const MODEL_RATIO: (f64, f64) =
    (steadyhand::analysis::MODEL_RATIO.min, steadyhand::analysis::MODEL_RATIO.max);

/// COUNT of `margins --mass-ratios` / `--friction-ratios`: grid points per axis.
pub const RATIO_COUNT: (usize, usize) = (1, 1_000);

/// `margins --hand-stiffness` (N/m).
pub const HAND_STIFFNESS_N_PER_M: (f64, f64) = (0.0, 1e6);

/// `margins --hand-damping` (N·s/m).
pub const HAND_DAMPING_NS_PER_M: (f64, f64) = (0.0, 1e4);

/// How a bound is written in a message: plain decimal (no exponent) where that is short.
fn show(v: f64) -> String {
    if v != 0.0 && (v.abs() < 1e-3 || v.abs() >= 1e9) { format!("{v:e}") } else { v.to_string() }
}

/// `s` as a number in `[lo, hi]` (or `(lo, hi]` with `open_low`), `unit` for the message.
fn real(s: &str, (lo, hi): (f64, f64), open_low: bool, unit: &str) -> Result<f64, String> {
    let bracket = if open_low { '(' } else { '[' };
    let range = format!("{bracket}{}, {}]{}", show(lo), show(hi), unit);
    let v: f64 = s.trim().parse().map_err(|_| format!("not a number; must be in {range}"))?;
    let above_low = if open_low { v > lo } else { v >= lo };
    if above_low && v <= hi { Ok(v) } else { Err(format!("must be in {range}")) }
}

/// `s` as an integer in `[lo, hi]`.
fn integer<T>(s: &str, (lo, hi): (T, T), unit: &str) -> Result<T, String>
where
    T: std::str::FromStr + PartialOrd + std::fmt::Display + Copy,
{
    let range = format!("[{lo}, {hi}]{unit}");
    let v: T = s.trim().parse().map_err(|_| format!("not an integer; must be in {range}"))?;
    if v >= lo && v <= hi { Ok(v) } else { Err(format!("must be in {range}")) }
}

/// `--rate`, see [`RATE_HZ`].
pub fn rate(s: &str) -> Result<f64, String> {
    real(s, RATE_HZ, false, " Hz")
}

/// `serve`/`device --duration`, see [`LIVE_DURATION_S`].
pub fn live_duration(s: &str) -> Result<f64, String> {
    real(s, LIVE_DURATION_S, true, " s")
}

/// `demo --duration`, see [`DEMO_DURATION_S`].
pub fn demo_duration(s: &str) -> Result<f64, String> {
    real(s, DEMO_DURATION_S, true, " s")
}

/// `sim`/`compare --duration`, see [`SIM_DURATION_S`].
pub fn sim_duration(s: &str) -> Result<f64, String> {
    real(s, SIM_DURATION_S, true, " s")
}

/// `--wait-for-peer`, see [`WAIT_FOR_PEER_S`].
pub fn wait_for_peer(s: &str) -> Result<f64, String> {
    real(s, WAIT_FOR_PEER_S, false, " s")
}

/// `--delay` of a live node or the demo, see [`ONE_WAY_DELAY_S`].
pub fn one_way_delay(s: &str) -> Result<f64, String> {
    real(s, ONE_WAY_DELAY_S, false, " s")
}

/// `--delay-estimate`, `margins --delay`, see [`ROUND_TRIP_S`].
pub fn round_trip(s: &str) -> Result<f64, String> {
    real(s, ROUND_TRIP_S, false, " s")
}

/// `--jitter`, see [`JITTER_S`].
pub fn jitter(s: &str) -> Result<f64, String> {
    real(s, JITTER_S, false, " s")
}

/// `--loss`, see [`LOSS`].
pub fn loss(s: &str) -> Result<f64, String> {
    real(s, LOSS, false, "")
}

/// `--max-force`, see [`MAX_FORCE_N`].
pub fn max_force(s: &str) -> Result<f64, String> {
    real(s, MAX_FORCE_N, true, " N")
}

/// `--watchdog-timeout-ms`, see [`WATCHDOG_TIMEOUT_MS`].
pub fn watchdog_timeout_ms(s: &str) -> Result<u64, String> {
    integer(s, WATCHDOG_TIMEOUT_MS, " ms")
}

/// `--watchdog-ramp-ms`, see [`WATCHDOG_RAMP_MS`].
pub fn watchdog_ramp_ms(s: &str) -> Result<u64, String> {
    integer(s, WATCHDOG_RAMP_MS, " ms")
}

/// `--seed`, see [`SEED`].
pub fn seed(s: &str) -> Result<u64, String> {
    integer(s, SEED, "")
}

/// `margins --order`, see [`ORDER`].
pub fn order(s: &str) -> Result<usize, String> {
    integer(s, ORDER, "")
}

/// `margins --hand-stiffness`, see [`HAND_STIFFNESS_N_PER_M`].
pub fn hand_stiffness(s: &str) -> Result<f64, String> {
    real(s, HAND_STIFFNESS_N_PER_M, false, " N/m")
}

/// `margins --hand-damping`, see [`HAND_DAMPING_NS_PER_M`].
pub fn hand_damping(s: &str) -> Result<f64, String> {
    real(s, HAND_DAMPING_NS_PER_M, false, " N·s/m")
}

/// `margins --mass-ratios` / `--friction-ratios` as LOW:HIGH:COUNT, log-spaced: LOW and HIGH
/// in [`MODEL_RATIO`], COUNT in [`RATIO_COUNT`].
pub fn model_ratios(s: &str) -> Result<Vec<f64>, String> {
    let parts: Vec<&str> = s.split(':').collect();
    let [lo, hi, n] = parts.as_slice() else {
        return Err(format!("expected LOW:HIGH:COUNT (got `{s}`)"));
    };
    let lo = real(lo, MODEL_RATIO, false, "").map_err(|e| format!("LOW {e}"))?;
    let hi = real(hi, MODEL_RATIO, false, "").map_err(|e| format!("HIGH {e}"))?;
    let n = integer(n, RATIO_COUNT, "").map_err(|e| format!("COUNT {e}"))?;
    steadyhand::analysis::log_space(lo, hi, n).map_err(|e| e.to_string())
}

/// `--realtime=PRIORITY`: a SCHED_FIFO priority.
pub const REALTIME_PRIORITY: (u8, u8) = (1, 99);

/// `--realtime`, see [`REALTIME_PRIORITY`].
pub fn realtime_priority(s: &str) -> Result<u8, String> {
    integer(s, REALTIME_PRIORITY, "")
}

/// Reach of a workspace map's poses (m): the core's `workspace::REACH`.
pub const REACH_M: (f64, f64) =
    (steadyhand::workspace::REACH.min, steadyhand::workspace::REACH.max);
/// Angle of a workspace map's poses (degrees).
pub const ANGLE_DEG: (f64, f64) = (-360.0, 360.0);
/// Poses along one axis of a workspace map.
pub const POSE_COUNT: (usize, usize) = (1, 100);

/// LOW:HIGH:COUNT, linearly spaced, each end within `range` (in `unit`).
fn linear_range(s: &str, range: (f64, f64), unit: &str) -> Result<Vec<f64>, String> {
    let parts: Vec<&str> = s.split(':').collect();
    let [lo, hi, n] = parts.as_slice() else {
        return Err(format!("expected LOW:HIGH:COUNT (got `{s}`)"));
    };
    let lo = real(lo, range, false, unit).map_err(|e| format!("LOW {e}"))?;
    let hi = real(hi, range, false, unit).map_err(|e| format!("HIGH {e}"))?;
    let n = integer(n, POSE_COUNT, "").map_err(|e| format!("COUNT {e}"))?;
    if n == 1 {
        return Ok(vec![lo]);
    }
    Ok((0..n).map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64).collect())
}

/// Reaches of a workspace map, LOW:HIGH:COUNT in metres.
pub fn reaches(s: &str) -> Result<Vec<f64>, String> {
    linear_range(s, REACH_M, " m")
}

/// Angles of a workspace map, LOW:HIGH:COUNT in degrees (returned in radians).
pub fn angles(s: &str) -> Result<Vec<f64>, String> {
    Ok(linear_range(s, ANGLE_DEG, "°")?.into_iter().map(f64::to_radians).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_are_inclusive_and_everything_else_is_refused() {
        assert_eq!(rate("1"), Ok(1.0));
        assert_eq!(rate("100000"), Ok(100_000.0));
        for bad in ["0.999", "100001", "1e-300", "1e-12", "nan", "NaN", "inf", "-inf", "", "x"] {
            let e = rate(bad).unwrap_err();
            assert!(e.contains("[1, 100000] Hz"), "{bad}: {e}");
        }
        assert!(live_duration("0").unwrap_err().contains("(0, 31536000] s"));
        assert_eq!(live_duration("1e7"), Ok(1e7));
        assert!(live_duration("1e300").unwrap_err().contains("(0, 31536000] s"));
        assert!(live_duration("-0.1").is_err());
        assert!(sim_duration("0").unwrap_err().contains("(0, 3600] s"));
        assert_eq!(loss("1"), Ok(1.0));
        for bad in ["nan", "-0.5", "1.01", "-0"] {
            // "-0" is 0.0 as a float and fine; the others are not.
            assert_eq!(loss(bad).is_ok(), bad == "-0", "{bad}");
        }
        assert!(jitter("-1").is_err() && jitter("nan").is_err() && jitter("0.01").is_ok());
        assert!(max_force("0").is_err() && max_force("20").is_ok());
        assert_eq!(watchdog_timeout_ms("0").unwrap_err(), "must be in [1, 60000] ms");
        assert!(watchdog_ramp_ms("-1").unwrap_err().contains("not an integer"));
        assert!(seed("9007199254740992").is_err() && seed("9007199254740991").is_ok());
        assert!(order("0").is_err() && order("16").is_ok() && order("17").is_err());
        assert_eq!(model_ratios("0.5:2:3").unwrap().len(), 3);
        for bad in ["0:1:3", "0.5:2:0", "0.5:1e9:3", "nan:2:3", "1:2", "0.5:2:1001"] {
            assert!(model_ratios(bad).is_err(), "{bad}");
        }
    }
}
