//! No compensation: the loop of paper eq. (1), delays in the characteristic equation.

use crate::compensator::{
    BackwardSample, DeviceCommand, DeviceHalf, EnvironmentHalf, ForwardSample, Latest,
};
use crate::model::Vector;

/// Sends the device state x_m, ẋ_m as it is and renders `α F_e(t − τ2)`.
#[derive(Debug, Clone)]
pub struct UncompensatedDeviceHalf {
    alpha: f64,
}

impl UncompensatedDeviceHalf {
    /// A device half with force gain α.
    pub fn new(alpha: f64) -> Self {
        Self { alpha }
    }
}

impl<const N: usize> DeviceHalf<N> for UncompensatedDeviceHalf {
    fn step(
        &mut self,
        x_m: &Vector<N>,
        v_m: &Vector<N>,
        received: &Latest<BackwardSample<N>>,
    ) -> DeviceCommand<N> {
        let received = received.get();
        let f_e = received.map_or_else(Vector::zeros, |s| s.f);
        DeviceCommand {
            f_e_recv: f_e * self.alpha,
            sample: ForwardSample { x: *x_m, v: *v_m, energy: 0.0, hand: None },
        }
    }
}

/// Feeds the VE the delayed device state, x_mr = x_m(t − τ1), and sends F_e back.
#[derive(Debug, Clone, Default)]
pub struct UncompensatedEnvironmentHalf;

impl UncompensatedEnvironmentHalf {
    /// The VE half (stateless).
    pub fn new() -> Self {
        Self
    }
}

impl<const N: usize> EnvironmentHalf<N> for UncompensatedEnvironmentHalf {
    fn reference(&mut self, received: &Latest<ForwardSample<N>>) -> (Vector<N>, Vector<N>) {
        let received = received.get();
        received.map_or_else(|| (Vector::zeros(), Vector::zeros()), |s| (s.x, s.v))
    }

    fn feedback(&mut self, f_e: &Vector<N>) -> BackwardSample<N> {
        BackwardSample { f: *f_e, energy: 0.0 }
    }
}
