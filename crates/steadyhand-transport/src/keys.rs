//! Key files: `steadyhand keygen --out NAME` writes the private key to `NAME` (64 hex digits,
//! mode 0600) and the public key to `NAME.pub`; the nodes read their own private key
//! (`--key NAME`) and their peer's public key (`--peer-key PEER.pub`, or the key itself in
//! hex).
//!
//! A private key file that anyone but its owner may read is refused, as ssh does: the key is
//! no longer private, and a node using it would trust a session anybody on the machine can
//! impersonate.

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
    key_from_hex(arg).map_err(|e| format!("--peer-key {arg}: no such file, and not a key: {e}"))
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
#[derive(Debug, Clone, Default)]
pub struct KeyOptions {
    /// This node's private key file (`--key`).
    pub key: Option<PathBuf>,
    /// Its peer's public keys, files or hex (`--peer-key`); a VE may take several.
    pub peer_keys: Vec<String>,
    /// A VE's file of authorised device keys (`--authorized-keys`), added to `peer_keys`.
    pub authorized_keys: Option<PathBuf>,
    /// A pre-shared key file both ends hold (`--psk`).
    pub psk: Option<PathBuf>,
    /// Clear text on purpose (`--insecure`).
    pub insecure: bool,
}

/// How a node's datagrams are protected, as every report says it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protection {
    /// Sealed and authenticated (Noise IK).
    Authenticated,
    /// Clear text (`--insecure`): anyone who can send from the peer's address speaks for it.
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

    /// The protection these options give a node on UDP (`local` false) or shared memory.
    pub fn protection(&self, local: bool) -> Protection {
        match (local, self.insecure) {
            (true, _) => Protection::Local,
            (false, true) => Protection::Insecure,
            (false, false) => Protection::Authenticated,
        }
    }

    /// The secure channel of a node on UDP: the device (`initiator`) initiates to its VE's
    /// key, the VE answers the devices whose keys it was given. UDP is authenticated unless
    /// `--insecure` says otherwise, so without keys this is an error that says what to give;
    /// `None` only with `--insecure`. The errors name the options (`--key`, `--peer-key`).
    pub fn udp_security(&self, initiator: bool) -> Result<Option<SecureConfig>, String> {
        if self.insecure {
            if self.any_key() {
                return Err(
                    "--insecure: clear text takes no keys (drop --insecure to use them)".into()
                );
            }
            return Ok(None);
        }
        let mut peer_keys =
            self.peer_keys.iter().map(|k| read_public_key(k)).collect::<Result<Vec<_>, _>>()?;
        if let Some(path) = &self.authorized_keys {
            if initiator {
                return Err("--authorized-keys is the VE's list of devices; a device names its \
                            VE with --peer-key"
                    .into());
            }
            peer_keys.extend(read_authorized_keys(path)?);
        }
        let key = match (&self.key, peer_keys.is_empty()) {
            (None, true) => {
                return Err(
                    "UDP sessions are authenticated: give --key NAME (this node's private \
                            key) and --peer-key PEER.pub (make pairs with `steadyhand keygen \
                            --out NAME`), or --insecure for clear text"
                        .into(),
                );
            }
            (None, false) => return Err("--peer-key needs --key (this node's private key)".into()),
            (Some(_), true) => return Err("--key needs --peer-key (the peer's public key)".into()),
            (Some(key), false) => key,
        };
        let local = read_private_key(key)?;
        // A node that named itself, or its own private key file, as its peer.
        for (i, peer_key) in peer_keys.iter().enumerate() {
            let given = match self.peer_keys.get(i) {
                Some(arg) => format!("--peer-key {arg}"),
                None => "--authorized-keys".to_owned(),
            };
            if *peer_key == local.public {
                return Err(format!("{given}: that is this node's own public key, not its peer's"));
            }
            if *peer_key == local.private {
                return Err(format!(
                    "{given}: that is this node's private key (--key); give the peer's public key"
                ));
            }
        }
        let role = match (initiator, peer_keys.as_slice()) {
            (true, [responder]) => Role::Initiator { responder: *responder },
            (true, _) => return Err("--peer-key: a device has one VE (give one key)".into()),
            (false, _) => Role::Responder { authorized: peer_keys },
        };
        let psk = self.psk.as_deref().map(read_psk).transpose()?;
        Ok(Some(SecureConfig { local, role, psk }))
    }

    /// Checks the options of a node on iceoryx2, which stays on this machine and is not
    /// authenticated: keys there are a mistake, said at once.
    pub fn check_local(&self) -> Result<(), String> {
        if self.any_key() {
            return Err("--key/--peer-key: iceoryx2 stays on this machine and is not \
                        authenticated (keys are for UDP)"
                .into());
        }
        Ok(())
    }
}
