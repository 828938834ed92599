//! A Python node's link options: its keyword arguments as the runtime's `LinkOptions` (the
//! command line's options, with the same defaults and the same checks), and their errors
//! said with the arguments' names; [`keygen`]; a host's errors as Python exceptions.

use pyo3::exceptions::{PyConnectionRefusedError, PyOSError};
use pyo3::prelude::*;
use steadyhand_runtime::link_options::{EmulationOptions, ZenohOptions};
use steadyhand_runtime::{Field, HostError, LinkOptions, NodeError, OptionsError};
use steadyhand_transport::keys::{KeyField, KeyOptions};

use super::value_err;
use crate::scenario_from_py;

/// The Python argument of a link option, as an error names it: its plain name
/// ([`Field::name`], the keyword argument), `insecure` said as the value that turns it on.
pub(crate) fn argument(field: Field) -> &'static str {
    match field {
        Field::Keys(KeyField::Insecure) => "insecure=True",
        other => other.name(),
    }
}

/// A link option's error, said with the arguments' names (a `steadyhand.Error`).
pub(crate) fn options_err(e: OptionsError) -> PyErr {
    value_err(e.describe(&argument, "steadyhand.keygen(path)"))
}

/// The link keyword arguments both nodes take.
pub(crate) struct LinkArgs<'a, 'py> {
    pub transport: &'a str,
    pub bind: Option<&'a str>,
    pub peer: Option<&'a str>,
    pub service: &'a str,
    pub with_shm: bool,
    pub delay: Option<f64>,
    pub profile: Option<&'a Bound<'py, PyAny>>,
    pub jitter: f64,
    pub loss: f64,
    pub seed: u64,
    pub key: Option<String>,
    pub peer_key: Option<&'a Bound<'py, PyAny>>,
    pub authorized_keys: Option<String>,
    pub psk: Option<String>,
    pub insecure: bool,
    pub zenoh_mode: &'a str,
    pub zenoh_connect: Vec<String>,
    pub zenoh_listen: Vec<String>,
    pub zenoh_scouting: bool,
    pub zenoh_scene: String,
    pub zenoh_user: Option<String>,
}

impl LinkArgs<'_, '_> {
    /// The runtime's options: what does not even parse (an address, a transport's name, a
    /// profile that is no scenario) is refused here naming its argument; the rest is checked
    /// where the runtime opens the link, with the command line's rules.
    pub(crate) fn options(&self) -> PyResult<LinkOptions> {
        let addr = |name: &str, a: Option<&str>| {
            a.map(|a| {
                a.parse::<std::net::SocketAddr>()
                    .map_err(|e| value_err(format!("{name} `{a}` is not an address: {e}")))
            })
            .transpose()
        };
        let peer_keys = match self.peer_key {
            None => Vec::new(),
            Some(k) if k.is_instance_of::<pyo3::types::PyString>() => vec![k.extract()?],
            Some(k) => k.extract::<Vec<String>>().map_err(|_| {
                value_err("peer_key must be a key file, a key in hex, or a list of them".into())
            })?,
        };
        Ok(LinkOptions {
            transport: self
                .transport
                .parse()
                .map_err(|e: String| value_err(format!("transport: {e}")))?,
            bind: addr("bind", self.bind)?,
            peer: addr("peer", self.peer)?,
            service: Some(self.service.to_owned()),
            with_shm: self.with_shm,
            zenoh: ZenohOptions {
                mode: self
                    .zenoh_mode
                    .parse()
                    .map_err(|e: String| value_err(format!("zenoh_mode: {e}")))?,
                connect: self.zenoh_connect.clone(),
                listen: self.zenoh_listen.clone(),
                scouting: self.zenoh_scouting,
                scene: self.zenoh_scene.clone(),
                user: self.zenoh_user.clone(),
            },
            emulation: EmulationOptions {
                delay: self.delay,
                profile: self.profile.map(scenario_from_py).transpose()?,
                jitter: self.jitter,
                loss: self.loss,
                seed: self.seed,
            },
            keys: KeyOptions {
                key: self.key.as_ref().map(Into::into),
                peer_keys,
                authorized_keys: self.authorized_keys.as_ref().map(Into::into),
                psk: self.psk.as_ref().map(Into::into),
                insecure: self.insecure,
            },
        })
    }
}

/// Writes a new static key pair: the private key to `path` (mode 0600) and the public key to
/// `path.pub`, as `steadyhand keygen --out path` does; returns the public key in hex. Refuses
/// to overwrite either file.
#[pyfunction]
pub fn keygen(path: std::path::PathBuf) -> PyResult<String> {
    steadyhand_transport::keys::write_key_pair(&path)
        .map(|k| steadyhand_transport::secure::to_hex(&k.public))
        .map_err(PyOSError::new_err)
}

/// A host error as a Python exception: opening or using the link is an `OSError`, a VE
/// that refused the device a seat `ConnectionRefusedError`, the rest `steadyhand.Error`.
pub(crate) fn host_err(e: HostError) -> PyErr {
    match e {
        HostError::Open { .. } | HostError::Link(_) | HostError::Send(_) | HostError::Recv(_) => {
            PyOSError::new_err(e.to_string())
        }
        HostError::Node(NodeError::Refused(_)) => PyConnectionRefusedError::new_err(e.to_string()),
        other => value_err(other.to_string()),
    }
}
