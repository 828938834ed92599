//! Live use from Python: the wire format ([`packets`]), the compensator halves and the VE as
//! building blocks for a VE (or device) prototyped in Python ([`halves`]), and the runtime's
//! nodes over real links ([`nodes`], their link options from keyword arguments in
//! [`options`]).
//!
//! Vectors cross the boundary as lists of `dof` floats. The core types are generic over the
//! number of degrees of freedom; each class here holds one monomorphized value per DOF
//! (1 to [`MAX_DOF`]) behind a small enum, or behind a trait object, chosen when it is built.

use pyo3::create_exception;
use pyo3::prelude::*;
use steadyhand_core::MAX_DOF;
use steadyhand_core::Vector;
use steadyhand_core::limits::PlausibleRange;

use crate::{Error, param_err};

create_exception!(
    steadyhand,
    DecodeError,
    Error,
    "A datagram that is not a valid steadyhand packet; the message names the cause (truncated, \
     bad magic, unknown version or kind, bad length, bad checksum, non-finite value, DOF \
     mismatch)."
);

pub(crate) fn value_err(msg: String) -> PyErr {
    Error::new_err(msg)
}

/// A Python vector `v` as `N` finite components, each in `range` (the plausible range of its
/// kind, `steadyhand_core::limits`: a 1e300 m position is a unit slip, not a state).
pub(crate) fn vector<const N: usize>(
    field: &str,
    v: &[f64],
    range: PlausibleRange,
) -> PyResult<Vector<N>> {
    if v.len() != N {
        return Err(value_err(format!("{field} has {} components, expected {N}", v.len())));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(value_err(format!("{field}[{i}] must be finite (got {})", v[i])));
    }
    range.check_all(field, v).map_err(param_err)?;
    Ok(Vector::<N>::from_column_slice(v))
}

/// A sample's energy value: any finite number.
pub(crate) fn energy(value: f64) -> PyResult<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(value_err(format!("energy must be finite (got {value})")))
    }
}

pub(crate) fn padded(field: &str, v: Option<Vec<f64>>, dof: usize) -> PyResult<[f64; MAX_DOF]> {
    let mut out = [0.0; MAX_DOF];
    if let Some(v) = v {
        if v.len() != dof {
            return Err(value_err(format!("{field} has {} components, expected {dof}", v.len())));
        }
        out[..dof].copy_from_slice(&v);
    }
    Ok(out)
}

pub(crate) fn check_dof(dof: usize) -> PyResult<()> {
    if (1..=MAX_DOF).contains(&dof) {
        Ok(())
    } else {
        Err(value_err(format!("dof must be 1..={MAX_DOF} (got {dof})")))
    }
}

/// Calls `$body` with `N` bound to the DOF of the enum value `$v` and its payload as `$x`.
macro_rules! per_dof {
    ($enum:ident, $v:expr, $x:ident => $body:expr) => {
        match $v {
            $enum::D1($x) => $body,
            $enum::D2($x) => $body,
            $enum::D3($x) => $body,
            $enum::D4($x) => $body,
            $enum::D5($x) => $body,
            $enum::D6($x) => $body,
        }
    };
}

/// Builds the enum variant for a runtime `dof` with `$make::<N>()`.
macro_rules! build_dof {
    ($enum:ident, $dof:expr, $make:ident ( $($arg:expr),* )) => {
        match $dof {
            1 => $enum::D1($make::<1>($($arg),*)?),
            2 => $enum::D2($make::<2>($($arg),*)?),
            3 => $enum::D3($make::<3>($($arg),*)?),
            4 => $enum::D4($make::<4>($($arg),*)?),
            5 => $enum::D5($make::<5>($($arg),*)?),
            6 => $enum::D6($make::<6>($($arg),*)?),
            n => return Err(value_err(format!("dof must be 1..={} (got {n})", steadyhand_core::MAX_DOF))),
        }
    };
}

pub mod halves;
pub mod nodes;
pub mod options;
pub mod packets;

pub use halves::{DeviceHalf, EnvironmentHalf, VirtualEnvironment};
pub use nodes::{DeviceNode, EnvironmentNode, enter_realtime, run_paced};
pub use options::keygen;
pub use packets::{Packet, decode_packet, encode_packet};
