//! Conversions between the core's nalgebra vectors, scenario arrays and rapier's glam types.

use rapier3d_f64::math::Vector;
use steadyhand_core::Vector as CoreVector;

/// A 3-component slice (validated to have 3 entries) as a rapier vector; missing components
/// read as 0.
pub(crate) fn vec3(v: &[f64]) -> Vector {
    let c = |i: usize| v.get(i).copied().unwrap_or(0.0);
    Vector::new(c(0), c(1), c(2))
}

/// A core 3-vector as a rapier vector.
pub(crate) fn to_rapier(v: &CoreVector<3>) -> Vector {
    Vector::new(v[0], v[1], v[2])
}

/// A rapier vector as a core 3-vector.
pub(crate) fn to_core(v: Vector) -> CoreVector<3> {
    CoreVector::<3>::new(v.x, v.y, v.z)
}

/// A rapier vector as an array.
pub(crate) fn to_array(v: Vector) -> [f64; 3] {
    [v.x, v.y, v.z]
}
