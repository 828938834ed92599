//! Packets from Python: [`encode_packet`], [`decode_packet`] and the decoded [`Packet`], the
//! wire format of `steadyhand_transport::packet` field by field.

use pyo3::prelude::*;
use pyo3::types::PyBytes;
use steadyhand_core::analysis::HandImpedance;
use steadyhand_transport::{
    ANY_USER, Body, DecodeError as RsDecodeError, DeviceState, EnvironmentForce,
    Packet as RsPacket, Refusal, decode, encode_to_vec,
};

use super::{DecodeError, check_dof, padded, value_err};
use crate::guarded;

/// A decoded steadyhand packet (see the wire-format table in the Rust docs of
/// `steadyhand_transport::packet`). Payload fields that the kind does not carry are None.
#[pyclass(frozen, module = "steadyhand._native", get_all)]
pub struct Packet {
    /// "hello", "bye", "heartbeat", "device_state", "environment_force" or "refused".
    kind: &'static str,
    /// Degrees of freedom.
    dof: usize,
    /// Sender's sequence number.
    sequence: u64,
    /// Sender's monotonic timestamp (ns).
    sent_ns: u64,
    /// Echo of the peer's last timestamp (ns), 0 if none.
    echo_ns: u64,
    /// x_h (device_state).
    x: Option<Vec<f64>>,
    /// ẋ_h (device_state).
    v: Option<Vec<f64>>,
    /// F_e (environment_force).
    f: Option<Vec<f64>>,
    /// Energy value (state packets).
    energy: Option<f64>,
    /// The online hand estimate (K̂_h, B̂_h) the device's model copy used (device_state with
    /// one).
    hand: Option<(f64, f64)>,
    /// Session id (hello, bye).
    session_id: Option<u64>,
    /// Step rate (hello).
    rate_hz: Option<f64>,
    /// The user of a shared VE (hello: asked for or given, 65535 = any; refused: asked for).
    user: Option<u16>,
    /// How many users the VE serves (hello: 0 from a device; refused).
    users: Option<u16>,
    /// Why a session was refused: "full", "taken", "no_such_user", "other_user" or "other_dof"
    /// (refused).
    reason: Option<&'static str>,
}

#[pymethods]
impl Packet {
    fn __repr__(&self) -> String {
        format!(
            "Packet(kind={:?}, dof={}, sequence={}, sent_ns={}, echo_ns={})",
            self.kind, self.dof, self.sequence, self.sent_ns, self.echo_ns
        )
    }
}

const REFUSALS: [(Refusal, &str); 5] = [
    (Refusal::Full, "full"),
    (Refusal::Taken, "taken"),
    (Refusal::NoSuchUser, "no_such_user"),
    (Refusal::OtherUser, "other_user"),
    (Refusal::OtherDof, "other_dof"),
];

fn packet_to_py(p: &RsPacket) -> Packet {
    let d = usize::from(p.dof);
    let mut out = Packet {
        kind: p.kind().name(),
        dof: d,
        sequence: p.sequence,
        sent_ns: p.sent_ns,
        echo_ns: p.echo_ns,
        x: None,
        v: None,
        f: None,
        energy: None,
        hand: None,
        session_id: None,
        rate_hz: None,
        user: None,
        users: None,
        reason: None,
    };
    match p.body {
        Body::Hello { session_id, rate_hz, user, users } => {
            out.session_id = Some(session_id);
            out.rate_hz = Some(rate_hz);
            out.user = Some(user);
            out.users = Some(users);
        }
        Body::Refused { session_id, user, users, reason } => {
            out.session_id = Some(session_id);
            out.user = Some(user);
            out.users = Some(users);
            out.reason = REFUSALS.iter().find(|(r, _)| *r == reason).map(|(_, n)| *n);
        }
        Body::Bye { session_id } => out.session_id = Some(session_id),
        Body::Heartbeat => {}
        Body::DeviceState(s) => {
            out.x = Some(s.x[..d].to_vec());
            out.v = Some(s.v[..d].to_vec());
            out.energy = Some(s.energy);
            out.hand = s.hand.map(|h| (h.stiffness, h.damping));
        }
        Body::EnvironmentForce(f) => {
            out.f = Some(f.f[..d].to_vec());
            out.energy = Some(f.energy);
        }
    }
    out
}

/// Encodes one packet. `kind` is "hello", "bye", "heartbeat", "device_state" (needs `x`,
/// `v`; `hand` = (K̂_h, B̂_h) adds an online hand estimate), "environment_force" (needs `f`)
/// or "refused" (needs `reason`); vectors have `dof` components. Raises Error for an unknown
/// kind or reason, a wrong length, a non-finite value or a negative hand estimate.
#[pyfunction]
#[pyo3(signature = (kind, dof, sequence, sent_ns, echo_ns=0, *, x=None, v=None, f=None,
                    energy=0.0, session_id=0, rate_hz=1000.0, user=ANY_USER, users=0,
                    reason=None, hand=None))]
#[allow(clippy::too_many_arguments)]
pub fn encode_packet<'py>(
    py: Python<'py>,
    kind: &str,
    dof: usize,
    sequence: u64,
    sent_ns: u64,
    echo_ns: u64,
    x: Option<Vec<f64>>,
    v: Option<Vec<f64>>,
    f: Option<Vec<f64>>,
    energy: f64,
    session_id: u64,
    rate_hz: f64,
    user: u16,
    users: u16,
    reason: Option<&str>,
    hand: Option<(f64, f64)>,
) -> PyResult<Bound<'py, PyBytes>> {
    guarded(|| {
        check_dof(dof)?;
        let need = |name: &str, v: &Option<Vec<f64>>| {
            if v.is_none() {
                Err(value_err(format!("a {kind} packet needs `{name}`")))
            } else {
                Ok(())
            }
        };
        let body = match kind {
            "hello" => Body::Hello { session_id, rate_hz, user, users },
            "refused" => {
                let reason =
                    reason.ok_or_else(|| value_err("a refused packet needs `reason`".into()))?;
                let reason =
                    REFUSALS.iter().find(|(_, n)| *n == reason).map(|(r, _)| *r).ok_or_else(
                        || {
                            value_err(format!(
                                "unknown refusal `{reason}` (expected full, taken, no_such_user, other_user or other_dof)"
                            ))
                        },
                    )?;
                Body::Refused { session_id, user, users, reason }
            }
            "bye" => Body::Bye { session_id },
            "heartbeat" => Body::Heartbeat,
            "device_state" => {
                need("x", &x)?;
                need("v", &v)?;
                Body::DeviceState(DeviceState {
                    x: padded("x", x, dof)?,
                    v: padded("v", v, dof)?,
                    energy,
                    hand: hand.map(|(stiffness, damping)| HandImpedance { stiffness, damping }),
                })
            }
            "environment_force" => {
                need("f", &f)?;
                Body::EnvironmentForce(EnvironmentForce { f: padded("f", f, dof)?, energy })
            }
            other => return Err(value_err(format!("unknown packet kind `{other}`"))),
        };
        let packet = RsPacket { dof: dof as u8, sequence, sent_ns, echo_ns, body };
        let bytes = encode_to_vec(&packet).map_err(|e| value_err(format!("cannot encode: {e}")))?;
        Ok(PyBytes::new(py, &bytes))
    })
}

/// Decodes one datagram; with `dof` given, a packet of another DOF is an error too. Raises
/// DecodeError (an Error) naming the cause; never accepts a damaged packet.
#[pyfunction]
#[pyo3(signature = (data, dof=None))]
pub fn decode_packet(data: &[u8], dof: Option<u8>) -> PyResult<Packet> {
    guarded(|| {
        let p = decode(data).map_err(|e: RsDecodeError| DecodeError::new_err(e.to_string()))?;
        if let Some(d) = dof
            && p.dof != d
        {
            return Err(DecodeError::new_err(format!("packet has {} DOF, expected {d}", p.dof)));
        }
        Ok(packet_to_py(&p))
    })
}
