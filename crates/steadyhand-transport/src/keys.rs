//! Key files: a key pair is the private key in a file `NAME` (64 hex digits, mode 0600) and the
//! public key in `NAME.pub` ([`write_key_pair`]); a node reads its own private key and its
//! peer's public key (a file, or the key itself in hex).
//!
//! A private key file that anyone but its owner may read is refused, as ssh does: the key is
//! no longer private, and a node using it would trust a session anybody on the machine can
//! impersonate.
//!
//! A node's key options ([`KeyOptions`]) are checked in one place, [`KeyOptions::security`],
//! whose errors ([`KeyError`]) name the option they are about ([`KeyField`]) without naming it
//! any one way: the command line renders them with its flags, Python with its arguments.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::secure::{KEY_LEN, Role, SecureConfig, StaticKeys, key_from_hex, to_hex};

/// The public key file next to private key file `private` (`NAME` → `NAME.pub`).
pub fn public_key_path(private: &Path) -> PathBuf {
    let mut name = private.as_os_str().to_owned();
    name.push(".pub");
    PathBuf::from(name)
}

/// Generates a key pair and writes it to `private` (mode 0600) and `private.pub`; refuses to
/// overwrite either file.
pub fn write_key_pair(private: &Path) -> Result<StaticKeys, String> {
    let keys = StaticKeys::generate().map_err(|e| e.to_string())?;
    let public = public_key_path(private);
    for path in [private, public.as_path()] {
        if path.exists() {
            return Err(format!(
                "{} exists; remove it first (keys are never overwritten)",
                path.display()
            ));
        }
    }
    write_file(private, &to_hex(&keys.private), 0o600)?;
    write_file(&public, &to_hex(&keys.public), 0o644)?;
    Ok(keys)
}

fn write_file(path: &Path, hex: &str, mode: u32) -> Result<(), String> {
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(mode);
    }
    #[cfg(not(unix))]
    let _ = mode;
    let mut file =
        options.open(path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
    writeln!(file, "{hex}").map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Reads a private key file: refused if others may read it.
pub fn read_private_key(path: &Path) -> Result<StaticKeys, String> {
    let private = read_secret(path, "private key")?;
    StaticKeys::from_private(private).map_err(|e| e.to_string())
}

/// Reads a pre-shared key file (64 hex digits, like a private key): refused if others may
/// read it.
pub fn read_psk(path: &Path) -> Result<[u8; KEY_LEN], String> {
    read_secret(path, "pre-shared key")
}

fn read_secret(path: &Path, what: &str) -> Result<[u8; KEY_LEN], String> {
    let meta = std::fs::metadata(path)
        .map_err(|e| format!("cannot read {what} {}: {e}", path.display()))?;
    if meta.is_dir() {
        // (Before the mode check, whose advice to chmod a directory would be wrong. A pipe,
        // `--psk <(pass show psk)`, is read as a file is.)
        return Err(format!("{what} {} is a directory, not a key file", path.display()));
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = meta.permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            return Err(format!(
                "refusing to read {what} {}: mode {mode:04o} lets others read it (chmod 600 {})",
                path.display(),
                path.display()
            ));
        }
    }
    let _ = meta;
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {what} {}: {e}", path.display()))?;
    key_from_hex(&text).map_err(|e| format!("{what} {}: {e}", path.display()))
}

/// A peer's public key: `arg` is a file holding it, or the key itself in hex.
pub fn read_public_key(arg: &str) -> Result<[u8; KEY_LEN], String> {
    let path = Path::new(arg);
    if path.exists() {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read public key {arg}: {e}"))?;
        return key_from_hex(&text).map_err(|e| format!("public key {arg}: {e}"));
    }
    key_from_hex(arg).map_err(|e| format!("{arg}: no such file, and not a key: {e}"))
}

/// Reads a file of authorised public keys (`--authorized-keys`): one key in hex per line;
/// blank lines and lines starting with `#` are skipped, and anything after the key on its
/// line is a comment (e.g. `3b6a… alice's glove`). An empty list is an error: a VE that lets
/// nobody in is a mistake.
pub fn read_authorized_keys(path: &Path) -> Result<Vec<[u8; KEY_LEN]>, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read authorised keys {}: {e}", path.display()))?;
    let mut keys = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let word = line.split_whitespace().next().unwrap_or_default();
        let key = key_from_hex(word)
            .map_err(|e| format!("authorised keys {} line {}: {e}", path.display(), i + 1))?;
        keys.push(key);
    }
    if keys.is_empty() {
        return Err(format!("authorised keys {}: no key in the file", path.display()));
    }
    Ok(keys)
}

/// A node's security options, as `serve`, `device` and the Python nodes take them.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct KeyOptions {
    /// This node's private key file.
    pub key: Option<PathBuf>,
    /// Its peer's public keys, files or hex; a VE may take several.
    pub peer_keys: Vec<String>,
    /// A VE's file of authorised device keys, added to `peer_keys`.
    pub authorized_keys: Option<PathBuf>,
    /// A pre-shared key file both ends hold.
    pub psk: Option<PathBuf>,
    /// Clear text on purpose.
    pub insecure: bool,
}

/// Which key option an error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyField {
    /// [`KeyOptions::key`].
    Key,
    /// [`KeyOptions::peer_keys`].
    PeerKey,
    /// [`KeyOptions::authorized_keys`].
    AuthorizedKeys,
    /// [`KeyOptions::psk`].
    Psk,
    /// [`KeyOptions::insecure`].
    Insecure,
}

impl KeyField {
    /// Its plain name, as [`KeyError`]'s `Display` uses it.
    pub fn name(self) -> &'static str {
        match self {
            KeyField::Key => "key",
            KeyField::PeerKey => "peer_key",
            KeyField::AuthorizedKeys => "authorized_keys",
            KeyField::Psk => "psk",
            KeyField::Insecure => "insecure",
        }
    }
}

/// Why a node's key options cannot work; [`KeyError::field`] says which option, and
/// [`KeyError::describe`] says it in the caller's names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum KeyError {
    /// Keys given with clear text asked for.
    InsecureWithKeys,
    /// A device given a VE's list of devices.
    AuthorizedKeysOnDevice,
    /// No keys, and clear text not asked for.
    NoKeys,
    /// Peer keys without this node's private key.
    PeerKeyWithoutKey,
    /// This node's private key without a peer key.
    KeyWithoutPeerKey,
    /// A peer key (the `i`-th given, or from the authorised list when `None`) is this
    /// node's own public key.
    OwnPublicKey(Option<String>),
    /// A peer key is this node's private key.
    OwnPrivateKey(Option<String>),
    /// A device given more than one VE key.
    DeviceWithManyPeers,
    /// Keys given for iceoryx2, which is local and not authenticated.
    KeysOverShm,
    /// A key file that could not be used: the reason names the file.
    File(KeyField, String),
}

impl KeyError {
    /// The option the error is about.
    pub fn field(&self) -> KeyField {
        match self {
            KeyError::InsecureWithKeys => KeyField::Insecure,
            KeyError::AuthorizedKeysOnDevice => KeyField::AuthorizedKeys,
            KeyError::NoKeys | KeyError::PeerKeyWithoutKey | KeyError::KeysOverShm => KeyField::Key,
            KeyError::KeyWithoutPeerKey | KeyError::DeviceWithManyPeers => KeyField::PeerKey,
            KeyError::OwnPublicKey(given) | KeyError::OwnPrivateKey(given) => match given {
                Some(_) => KeyField::PeerKey,
                None => KeyField::AuthorizedKeys,
            },
            KeyError::File(field, _) => *field,
        }
    }

    /// The message, naming each option with `name` (the command line's `--peer-key`,
    /// Python's `peer_key=`) and the way to make a key pair with `keygen`.
    pub fn describe(&self, name: &dyn Fn(KeyField) -> &'static str, keygen: &str) -> String {
        use KeyField as F;
        let given = |g: &Option<String>| match g {
            Some(arg) => format!("{} {arg}", name(F::PeerKey)),
            None => name(F::AuthorizedKeys).to_owned(),
        };
        match self {
            KeyError::InsecureWithKeys => format!(
                "{}: clear text takes no keys (drop {} to use them)",
                name(F::Insecure),
                name(F::Insecure)
            ),
            KeyError::AuthorizedKeysOnDevice => format!(
                "{} is the VE's list of devices; a device names its VE with {}",
                name(F::AuthorizedKeys),
                name(F::PeerKey)
            ),
            KeyError::NoKeys => format!(
                "UDP sessions are authenticated: give {} (this node's private key) and {} (the \
                 peer's public key; make pairs with {keygen}), or {} for clear text",
                name(F::Key),
                name(F::PeerKey),
                name(F::Insecure)
            ),
            KeyError::PeerKeyWithoutKey => {
                format!("{} needs {} (this node's private key)", name(F::PeerKey), name(F::Key))
            }
            KeyError::KeyWithoutPeerKey => {
                format!("{} needs {} (the peer's public key)", name(F::Key), name(F::PeerKey))
            }
            KeyError::OwnPublicKey(g) => {
                format!("{}: that is this node's own public key, not its peer's", given(g))
            }
            KeyError::OwnPrivateKey(g) => format!(
                "{}: that is this node's private key ({}); give the peer's public key",
                given(g),
                name(F::Key)
            ),
            KeyError::DeviceWithManyPeers => {
                format!("{}: a device has one VE (give one key)", name(F::PeerKey))
            }
            KeyError::KeysOverShm => format!(
                "{}/{}: iceoryx2 stays on this machine and is not authenticated (keys are for \
                 UDP and Zenoh)",
                name(F::Key),
                name(F::PeerKey)
            ),
            KeyError::File(field, reason) => format!("{}: {reason}", name(*field)),
        }
    }
}

impl std::fmt::Display for KeyError {
    /// [`KeyError::describe`] with the options' plain names ([`KeyField::name`]).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.describe(&|field| field.name(), "keygen"))
    }
}

impl std::error::Error for KeyError {}

/// How a node's datagrams are protected, as every report says it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protection {
    /// Sealed and authenticated (Noise IK).
    Authenticated,
    /// Clear text: anyone who can send from the peer's address speaks for it.
    Insecure,
    /// iceoryx2 shared memory: on this machine only, not authenticated.
    Local,
}

impl Protection {
    /// Its name in reports and recordings.
    pub fn name(self) -> &'static str {
        match self {
            Protection::Authenticated => "authenticated",
            Protection::Insecure => "insecure",
            Protection::Local => "local",
        }
    }
}

impl KeyOptions {
    /// Whether any key option was given.
    fn any_key(&self) -> bool {
        self.key.is_some()
            || !self.peer_keys.is_empty()
            || self.authorized_keys.is_some()
            || self.psk.is_some()
    }

    /// The protection these options give a node on a network (`local` false) or on
    /// iceoryx2.
    pub fn protection(&self, local: bool) -> Protection {
        match (local, self.insecure) {
            (true, _) => Protection::Local,
            (false, true) => Protection::Insecure,
            (false, false) => Protection::Authenticated,
        }
    }

    /// The secure channel of a node, on a network (`local` false: UDP, Zenoh) or on
    /// iceoryx2 (`local`: no keys there, said at once): the device (`initiator`) initiates to
    /// its VE's key, the VE answers the devices whose keys it was given. A network is
    /// authenticated unless `insecure` says otherwise, so without keys this is an error that
    /// says what to give; `None` with `insecure`, and on iceoryx2.
    pub fn security(&self, initiator: bool, local: bool) -> Result<Option<SecureConfig>, KeyError> {
        if local {
            return if self.any_key() { Err(KeyError::KeysOverShm) } else { Ok(None) };
        }
        if self.insecure {
            return if self.any_key() { Err(KeyError::InsecureWithKeys) } else { Ok(None) };
        }
        let file = |field: KeyField| move |reason: String| KeyError::File(field, reason);
        let mut peer_keys = self
            .peer_keys
            .iter()
            .map(|k| read_public_key(k).map_err(file(KeyField::PeerKey)))
            .collect::<Result<Vec<_>, _>>()?;
        if let Some(path) = &self.authorized_keys {
            if initiator {
                return Err(KeyError::AuthorizedKeysOnDevice);
            }
            peer_keys.extend(read_authorized_keys(path).map_err(file(KeyField::AuthorizedKeys))?);
        }
        let key = match (&self.key, peer_keys.is_empty()) {
            (None, true) => return Err(KeyError::NoKeys),
            (None, false) => return Err(KeyError::PeerKeyWithoutKey),
            (Some(_), true) => return Err(KeyError::KeyWithoutPeerKey),
            (Some(key), false) => key,
        };
        let local = read_private_key(key).map_err(file(KeyField::Key))?;
        // A node that named itself, or its own private key file, as its peer.
        for (i, peer_key) in peer_keys.iter().enumerate() {
            let given = self.peer_keys.get(i).cloned();
            if *peer_key == local.public {
                return Err(KeyError::OwnPublicKey(given));
            }
            if *peer_key == local.private {
                return Err(KeyError::OwnPrivateKey(given));
            }
        }
        let role = match (initiator, peer_keys.as_slice()) {
            (true, [responder]) => Role::Initiator { responder: *responder },
            (true, _) => return Err(KeyError::DeviceWithManyPeers),
            (false, _) => Role::Responder { authorized: peer_keys },
        };
        let psk = self.psk.as_deref().map(read_psk).transpose().map_err(file(KeyField::Psk))?;
        Ok(Some(SecureConfig { local, role, psk }))
    }
}
