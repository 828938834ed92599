//! Conversions between the core's compensator samples (`Vector<N>`) and the packet payloads
//! (fixed `[f64; MAX_DOF]` arrays on the wire, zero beyond N).

use steadyhand_core::{BackwardSample, ForwardSample, Vector};

use crate::packet::{DeviceState, EnvironmentForce, MAX_DOF};

fn to_array<const N: usize>(v: &Vector<N>) -> [f64; MAX_DOF] {
    let mut out = [0.0; MAX_DOF];
    out[..N].copy_from_slice(v.as_slice());
    out
}

fn to_vector<const N: usize>(a: &[f64; MAX_DOF]) -> Vector<N> {
    Vector::<N>::from_column_slice(&a[..N])
}

/// x_h, ẋ_h (energy, and the online hand estimate) as a DeviceState payload.
impl<const N: usize> From<&ForwardSample<N>> for DeviceState {
    fn from(s: &ForwardSample<N>) -> Self {
        DeviceState { x: to_array(&s.x), v: to_array(&s.v), energy: s.energy, hand: s.hand }
    }
}

/// A DeviceState payload as the VE half's input (its first N components).
impl<const N: usize> From<&DeviceState> for ForwardSample<N> {
    fn from(p: &DeviceState) -> Self {
        ForwardSample { x: to_vector(&p.x), v: to_vector(&p.v), energy: p.energy, hand: p.hand }
    }
}

/// F_e (and energy) as an EnvironmentForce payload.
impl<const N: usize> From<&BackwardSample<N>> for EnvironmentForce {
    fn from(s: &BackwardSample<N>) -> Self {
        EnvironmentForce { f: to_array(&s.f), energy: s.energy }
    }
}

/// An EnvironmentForce payload as the device half's input (its first N components).
impl<const N: usize> From<&EnvironmentForce> for BackwardSample<N> {
    fn from(p: &EnvironmentForce) -> Self {
        BackwardSample { f: to_vector(&p.f), energy: p.energy }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_round_trip_through_payloads_and_pad_with_zeros() {
        let s = ForwardSample::<2> {
            x: Vector::<2>::new(0.1, -0.2),
            v: Vector::<2>::new(3.0, 4.0),
            energy: 0.5,
            hand: None,
        };
        let p = DeviceState::from(&s);
        assert_eq!(p.x, [0.1, -0.2, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(ForwardSample::<2>::from(&p), s);
        let b = BackwardSample::<3> { f: Vector::<3>::new(1.0, 2.0, 3.0), energy: -1.0 };
        let e = EnvironmentForce::from(&b);
        assert_eq!(e.f[3..], [0.0; 3]);
        assert_eq!(BackwardSample::<3>::from(&e), b);
    }
}
