//! The master-model-based Smith predictor (MMSP), paper §3.1, figure 3.

use crate::analysis::HandImpedance;
use crate::compensator::{
    BackwardSample, CompensatorParams, DeviceCommand, DeviceHalf, EnvironmentHalf, ForwardSample,
    Latest,
};
use crate::error::ParamError;
use crate::hand::{HandEstimateKind, HandEstimator, HandParams};
use crate::model::{MassDamper, Vector};

/// MMSP device half (paper eq. 4).
///
/// Runs a local model `M̂ ẍ_c + B̂ ẋ_c = α F_e(t − τ2(t))` driven by the force that has
/// arrived, and sends `x_h = x_m + x_c`, `ẋ_h = ẋ_m + ẋ_c`. With M̂ = M and B̂ = B the
/// model cancels the fed-back force exactly, so the x_h stream depends on F_h alone:
///
/// ```
/// use steadyhand_core::{BackwardSample, CompensatorParams, DeviceHalf, Latest, MassDamper,
///     MassDamperParams, MmspDeviceHalf, Vector};
///
/// let model = MassDamperParams::new(0.2, 3.0).unwrap(); // M̂ = M, B̂ = B
/// let params = CompensatorParams::new(model, 1.0);
/// let (dt, f_h) = (1e-3, Vector::<1>::new(1.0));
/// let run = |f_e: f64| {
///     let mut device = MassDamper::<1>::new(model, dt).unwrap();
///     let mut half = MmspDeviceHalf::<1>::new(&params, dt).unwrap();
///     let force = Latest::of(BackwardSample { f: Vector::<1>::new(f_e), energy: 0.0 });
///     let mut x_h = 0.0;
///     for _ in 0..1000 {
///         let cmd = half.step(&device.x, &device.v, &force);
///         device.step(&(f_h - cmd.f_e_recv)); // the device is pushed with −α F_e(t − τ2)
///         x_h = cmd.sample.x[0];
///     }
///     (x_h, device.x[0])
/// };
/// let (free, pushed) = (run(0.0), run(5.0));
/// assert!((free.0 - pushed.0).abs() < 1e-12, "x_h does not see F_e");
/// assert!(pushed.1 < free.1, "the device itself does");
/// ```
///
/// With a hand estimate (K̂_h, B̂_h in `params.hand`, [`crate::hand`]) the copy is the
/// operator-aware one, `M̂ ẍ_c + (B̂ + B̂_h) ẋ_c + K̂_h x_c = α F_e(t − τ2)`.
#[derive(Debug, Clone)]
pub struct MmspDeviceHalf<const N: usize> {
    /// The model copy; its state is x_c, ẋ_c.
    model: MassDamper<N>,
    alpha: f64,
    /// K̂_h, B̂_h; none: plain MMSP (and bit for bit its arithmetic).
    hand: Option<HandParams>,
    /// With `estimate = "online"`: what moves `hand` every step.
    estimator: Option<HandEstimator<N>>,
}

impl<const N: usize> MmspDeviceHalf<N> {
    /// A device half with model (M̂, B̂), gain α and hand estimate from `params`, stepping at
    /// `dt`.
    pub fn new(params: &CompensatorParams, dt: f64) -> Result<Self, ParamError> {
        params.validate()?;
        let estimator = match params.hand {
            Some(h) if h.estimate == HandEstimateKind::Online => {
                Some(HandEstimator::new(&h, params.model, dt)?)
            }
            _ => None,
        };
        Ok(Self {
            model: MassDamper::new(params.model, dt)?,
            alpha: params.alpha,
            hand: params.hand,
            estimator,
        })
    }

    /// The hand estimate the copy uses now (K̂_h, B̂_h), if any.
    pub fn hand(&self) -> Option<HandParams> {
        self.hand
    }

    /// The model's position x_c (m).
    pub fn x_c(&self) -> &Vector<N> {
        &self.model.x
    }
}

impl<const N: usize> DeviceHalf<N> for MmspDeviceHalf<N> {
    /// Eq. (4): x_h\[k\] = x_m\[k\] + x_c\[k\], then x_c advances under α F_e(t − τ2) — the same
    /// force the device feels during this step.
    fn step(
        &mut self,
        x_m: &Vector<N>,
        v_m: &Vector<N>,
        received: &Latest<BackwardSample<N>>,
    ) -> DeviceCommand<N> {
        let received = received.get();
        let f_e = received.map_or_else(Vector::zeros, |s| s.f);
        let f_e_recv = f_e * self.alpha;
        // Online: the fit of the hand so far sets this step's estimate, and the sample tells
        // the VE's copy which one was used.
        let mut sent = None;
        if let Some(estimator) = &mut self.estimator {
            let h = estimator.step(x_m, v_m, &f_e_recv);
            self.hand = Some(h);
            sent = Some(HandImpedance { stiffness: h.stiffness, damping: h.damping });
        }
        let sample =
            ForwardSample { x: x_m + self.model.x, v: v_m + self.model.v, energy: 0.0, hand: sent };
        self.model.step(&model_input(&f_e_recv, self.hand.as_ref(), &self.model));
        DeviceCommand { f_e_recv, sample }
    }
}

/// MMSP VE half (paper eq. 5).
///
/// Runs a second copy of the model driven by the VE's own current force,
/// `M̂ ẍ_s + B̂ ẋ_s = α F_e(t)`, and feeds the VE `x_mr = x_h(t − τ1(t)) − x_s`
/// (velocity likewise). Combined with eq. (4) this gives eq. (8): the VE touches a passive
/// mass-damper (M̂, B̂) driven by F_h(t − τ1(t)), whatever the delays do.
///
/// With a hand estimate the copy is `M̂ ẍ_s + (B̂ + B̂_h) ẋ_s + K̂_h x_s = α F_e(t)`, the same
/// as the device's, and the VE touches a passive mass-spring-damper anchored at the delayed
/// hand target instead ([`crate::hand`]).
#[derive(Debug, Clone)]
pub struct MmspEnvironmentHalf<const N: usize> {
    /// The model copy; its state is x_s, ẋ_s.
    model: MassDamper<N>,
    alpha: f64,
    /// K̂_h, B̂_h; none: plain MMSP.
    hand: Option<HandParams>,
}

impl<const N: usize> MmspEnvironmentHalf<N> {
    /// A VE half with model (M̂, B̂), gain α and hand estimate from `params`, stepping at `dt`.
    pub fn new(params: &CompensatorParams, dt: f64) -> Result<Self, ParamError> {
        params.validate()?;
        Ok(Self {
            model: MassDamper::new(params.model, dt)?,
            alpha: params.alpha,
            hand: params.hand,
        })
    }
}

/// The input a model copy integrates over one step: α F_e, less the estimated hand's pull
/// `K̂_h x + B̂_h ẋ` at the copy's state at the start of the step (held over the step, as the
/// simulator holds the hand's force). Without an estimate, α F_e itself.
#[inline]
fn model_input<const N: usize>(
    alpha_f_e: &Vector<N>,
    hand: Option<&HandParams>,
    copy: &MassDamper<N>,
) -> Vector<N> {
    match hand {
        Some(hand) => alpha_f_e - hand.pull(&copy.x, &copy.v),
        None => *alpha_f_e,
    }
}

impl<const N: usize> EnvironmentHalf<N> for MmspEnvironmentHalf<N> {
    /// x_mr = x_h(t − τ1) − x_s, ẋ_mr = ẋ_h(t − τ1) − ẋ_s. A sample carrying the device's
    /// online hand estimate sets this copy's (the device's copy used it with that sample),
    /// clamped to `[0, max_stiffness] × [0, max_damping]` of this side's `[model.hand]`.
    fn reference(&mut self, received: &Latest<ForwardSample<N>>) -> (Vector<N>, Vector<N>) {
        let received = received.get();
        if let Some(sent) = received.and_then(|s| s.hand) {
            // The device's copy is the one that knows the hand: follow it even where this
            // side was given no estimate (or a fixed one), within this side's own limits —
            // a sample that comes this far is from the authenticated peer, and the limits
            // keep even its mistakes a passive copy.
            let h = self.hand.get_or_insert_with(HandParams::online);
            let within =
                |value: f64, max: f64| if value.is_finite() { value.clamp(0.0, max) } else { 0.0 };
            h.stiffness = within(sent.stiffness, h.max_stiffness);
            h.damping = within(sent.damping, h.max_damping);
        }
        match received {
            Some(s) => (s.x - self.model.x, s.v - self.model.v),
            None => (-self.model.x, -self.model.v),
        }
    }

    /// Advances x_s under α F_e(t) (the force of this same step: no algebraic loop) and
    /// sends F_e back.
    fn feedback(&mut self, f_e: &Vector<N>) -> BackwardSample<N> {
        let alpha_f_e = f_e * self.alpha;
        self.model.step(&model_input(&alpha_f_e, self.hand.as_ref(), &self.model));
        BackwardSample { f: *f_e, energy: 0.0 }
    }

    /// x_s ← x_s + dx, ẋ_s ← ẋ_s + dv, so x_mr = x_h(t − τ1) − x_s moves by −dx (and ẋ_mr by
    /// −dv) from now on; the model copy then runs on from that state under α F_e as before.
    fn offset_reference(&mut self, dx: &Vector<N>, dv: &Vector<N>) -> bool {
        self.model.x += dx;
        self.model.v += dv;
        true
    }
}
