//! Conversions between the core's compensator samples and the transport's packet payloads
//! (fixed `[f64; MAX_DOF]` arrays on the wire, `Vector<N>` in the core).

use steadyhand_core::{BackwardSample, ForwardSample, Vector};
use steadyhand_transport::{DeviceState, EnvironmentForce, MAX_DOF};

fn to_array<const N: usize>(v: &Vector<N>) -> [f64; MAX_DOF] {
    let mut out = [0.0; MAX_DOF];
    out[..N].copy_from_slice(v.as_slice());
    out
}

fn to_vector<const N: usize>(a: &[f64; MAX_DOF]) -> Vector<N> {
    Vector::<N>::from_column_slice(&a[..N])
}

/// x_h, ẋ_h (and energy) as a DeviceState payload.
pub fn device_state<const N: usize>(s: &ForwardSample<N>) -> DeviceState {
    DeviceState { x: to_array(&s.x), v: to_array(&s.v), energy: s.energy }
}

/// A DeviceState payload as the VE half's input.
pub fn forward_sample<const N: usize>(p: &DeviceState) -> ForwardSample<N> {
    ForwardSample { x: to_vector(&p.x), v: to_vector(&p.v), energy: p.energy }
}

/// F_e (and energy) as an EnvironmentForce payload.
pub fn environment_force<const N: usize>(s: &BackwardSample<N>) -> EnvironmentForce {
    EnvironmentForce { f: to_array(&s.f), energy: s.energy }
}

/// An EnvironmentForce payload as the device half's input.
pub fn backward_sample<const N: usize>(p: &EnvironmentForce) -> BackwardSample<N> {
    BackwardSample { f: to_vector(&p.f), energy: p.energy }
}
