//! What the emulator does to frames: [`EmulatorConfig`] and its validation.

use steadyhand_core::delay::DelayProfile;
use thiserror::Error;

/// Random extra delay added to the profile's delay, in seconds. The total is clamped at 0.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Jitter {
    /// No jitter.
    #[default]
    None,
    /// Uniform on `[low, high]`.
    Uniform {
        /// Smallest extra delay (may be negative).
        low: f64,
        /// Largest extra delay.
        high: f64,
    },
    /// Normal with the given mean and standard deviation.
    Normal {
        /// Mean extra delay.
        mean: f64,
        /// Standard deviation (≥ 0).
        std_dev: f64,
    },
}

impl Jitter {
    /// The largest extra delay it adds in practice (s): `high` for uniform jitter, the mean
    /// plus six standard deviations for normal jitter (one frame in 10⁹ goes beyond).
    pub fn max_extra(&self) -> f64 {
        match *self {
            Jitter::None => 0.0,
            Jitter::Uniform { high, .. } => high.max(0.0),
            Jitter::Normal { mean, std_dev } => (mean + 6.0 * std_dev).max(0.0),
        }
    }
}

/// Which frames are dropped.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Loss {
    /// Nothing is lost.
    #[default]
    None,
    /// Each frame is lost independently with probability `p`.
    Bernoulli {
        /// Loss probability.
        p: f64,
    },
    /// Gilbert–Elliott two-state bursts. Per frame: the frame is lost with the current
    /// state's loss probability, then the state moves good → bad with `p_gb` or bad → good
    /// with `p_bg`. With `loss_good = 0` and `loss_bad = 1` bursts last `1 / p_bg` frames on
    /// average and the long-run loss rate is `p_gb / (p_gb + p_bg)`. Starts in the good state.
    GilbertElliott {
        /// Probability of moving from good to bad after a frame.
        p_gb: f64,
        /// Probability of moving from bad to good after a frame.
        p_bg: f64,
        /// Loss probability in the good state.
        loss_good: f64,
        /// Loss probability in the bad state.
        loss_bad: f64,
    },
}

/// The emulated network. Frames are delayed by `delay.at(send_time) + jitter` (send time read
/// from the emulator's clock), lost per `loss`, and duplicated with probability `duplicate`
/// (the copy gets its own jitter draw). All randomness comes from one ChaCha8 generator seeded
/// with `seed`, so a run is reproducible.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// The base delay τ(t), seconds.
    pub delay: DelayProfile,
    /// Extra random delay.
    pub jitter: Jitter,
    /// Frame loss model.
    pub loss: Loss,
    /// Probability that a delivered frame is delivered twice.
    pub duplicate: f64,
    /// Seed of the random generator.
    pub seed: u64,
    /// Most frames held at once; a frame arriving when full is dropped and counted.
    pub capacity: usize,
}

impl Default for EmulatorConfig {
    /// No delay, jitter, loss or duplication; seed 0; capacity [`DEFAULT_CAPACITY`].
    fn default() -> Self {
        EmulatorConfig {
            delay: DelayProfile::Constant { delay: 0.0 },
            jitter: Jitter::None,
            loss: Loss::None,
            duplicate: 0.0,
            seed: 0,
            capacity: DEFAULT_CAPACITY,
        }
    }
}

/// Default [`EmulatorConfig::capacity`]: 4096 frames, 4 s of a 1 kHz stream.
pub const DEFAULT_CAPACITY: usize = 4096;

/// Why an [`EmulatorConfig`] was rejected.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EmulatorConfigError {
    /// The delay profile is invalid (the core's message).
    #[error("emulator delay: {0}")]
    Delay(String),
    /// A probability outside `[0, 1]` or NaN.
    #[error("{field} must be a probability in [0, 1] (got {value})")]
    Probability {
        /// Which field.
        field: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// A jitter parameter that is non-finite, a negative standard deviation, or `low > high`.
    #[error("jitter.{field} is invalid (got {value})")]
    Jitter {
        /// Which parameter.
        field: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// Capacity 0.
    #[error("capacity must be at least 1")]
    ZeroCapacity,
}

fn probability(field: &'static str, value: f64) -> Result<(), EmulatorConfigError> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(EmulatorConfigError::Probability { field, value })
    }
}

fn jitter_finite(field: &'static str, value: f64) -> Result<(), EmulatorConfigError> {
    if value.is_finite() { Ok(()) } else { Err(EmulatorConfigError::Jitter { field, value }) }
}

/// Most frames a live node's emulator holds ([`EmulatorConfig::live`]): a minute of a 1 kHz
/// stream, the longest one-way delay the nodes take.
pub const LIVE_CAPACITY: usize = 1 << 16;
/// Largest jitter a live node's emulator takes (s): more than 10 s is not jitter.
pub const MAX_LIVE_JITTER: f64 = 10.0;
/// Longest one-way delay a live node's emulator takes (s): a scenario's longest delay
/// (`steadyhand_core::limits::DELAY`), about what [`LIVE_CAPACITY`] holds of a 1 kHz stream.
pub const MAX_LIVE_DELAY: f64 = steadyhand_core::limits::DELAY.max;

impl EmulatorConfig {
    /// Whether it changes nothing: no delay (τ = 0 throughout), jitter, loss or duplication.
    /// [`super::Emulated`] then hands every frame straight to the wrapped link.
    pub fn is_transparent(&self) -> bool {
        self.delay.max_delay() == 0.0
            && matches!(self.jitter, Jitter::None)
            && matches!(self.loss, Loss::None)
            && self.duplicate == 0.0
    }

    /// The emulator of a live node's outgoing link as `serve`, `device` and the Python nodes
    /// set it up from their options: the delay profile, an extra delay uniform in
    /// `[0, jitter]` seconds (0: none; at most [`MAX_LIVE_JITTER`]; the delay at most
    /// [`MAX_LIVE_DELAY`]), each frame lost with
    /// probability `loss`, the generator seeded with `seed`, room for [`LIVE_CAPACITY`]
    /// frames. Validated.
    pub fn live(
        delay: DelayProfile,
        jitter: f64,
        loss: f64,
        seed: u64,
    ) -> Result<Self, EmulatorConfigError> {
        if !(0.0..=MAX_LIVE_JITTER).contains(&jitter) {
            return Err(EmulatorConfigError::Jitter { field: "high", value: jitter });
        }
        // (A delay that is not even valid fails `validate` below.)
        if delay.max_delay() > MAX_LIVE_DELAY {
            return Err(EmulatorConfigError::Delay(format!(
                "a one-way delay of up to {}; a live node's is at most {MAX_LIVE_DELAY} s",
                steadyhand_core::limits::DELAY.quantity(delay.max_delay())
            )));
        }
        let config = EmulatorConfig {
            delay,
            jitter: if jitter > 0.0 {
                Jitter::Uniform { low: 0.0, high: jitter }
            } else {
                Jitter::None
            },
            loss: if loss != 0.0 { Loss::Bernoulli { p: loss } } else { Loss::None },
            duplicate: 0.0,
            seed,
            capacity: LIVE_CAPACITY,
        };
        config.validate()?;
        Ok(config)
    }

    /// The longest a frame is held (s): the profile's largest delay plus the jitter's
    /// [`Jitter::max_extra`].
    pub fn max_hold(&self) -> f64 {
        self.delay.max_delay() + self.jitter.max_extra()
    }

    /// Checks every field; see [`EmulatorConfigError`].
    pub fn validate(&self) -> Result<(), EmulatorConfigError> {
        self.delay.validate("delay").map_err(|e| EmulatorConfigError::Delay(e.to_string()))?;
        match self.jitter {
            Jitter::None => {}
            Jitter::Uniform { low, high } => {
                jitter_finite("low", low)?;
                jitter_finite("high", high)?;
                if low > high {
                    return Err(EmulatorConfigError::Jitter { field: "low", value: low });
                }
            }
            Jitter::Normal { mean, std_dev } => {
                jitter_finite("mean", mean)?;
                jitter_finite("std_dev", std_dev)?;
                if std_dev < 0.0 {
                    return Err(EmulatorConfigError::Jitter { field: "std_dev", value: std_dev });
                }
            }
        }
        match self.loss {
            Loss::None => {}
            Loss::Bernoulli { p } => probability("loss.p", p)?,
            Loss::GilbertElliott { p_gb, p_bg, loss_good, loss_bad } => {
                probability("loss.p_gb", p_gb)?;
                probability("loss.p_bg", p_bg)?;
                probability("loss.loss_good", loss_good)?;
                probability("loss.loss_bad", loss_bad)?;
            }
        }
        probability("duplicate", self.duplicate)?;
        if self.capacity == 0 {
            return Err(EmulatorConfigError::ZeroCapacity);
        }
        Ok(())
    }
}
