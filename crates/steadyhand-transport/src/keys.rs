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

/// The secure channel a node asks for with its own private key file `key`, its peer's public
/// keys `peer_keys` (files or hex) and an optional pre-shared key file `psk`; `None` when it
/// gives neither key (clear text). A device (`initiator`) has exactly one peer, its VE; a VE
/// takes the devices it lets in. The errors name the option (`--key`, `--peer-key`).
pub fn secure_config(
    initiator: bool,
    key: Option<&Path>,
    peer_keys: &[String],
    psk: Option<&Path>,
) -> Result<Option<SecureConfig>, String> {
    let key = match (key, peer_keys.is_empty()) {
        (None, true) => return Ok(None),
        (None, false) => return Err("--peer-key needs --key (this node's private key)".into()),
        (Some(_), true) => return Err("--key needs --peer-key (the peer's public key)".into()),
        (Some(key), false) => key,
    };
    let local = read_private_key(key)?;
    let peers = peer_keys.iter().map(|k| read_public_key(k)).collect::<Result<Vec<_>, _>>()?;
    let role = match (initiator, peers.as_slice()) {
        (true, [responder]) => Role::Initiator { responder: *responder },
        (true, _) => return Err("--peer-key: a device has one VE (give one key)".into()),
        (false, _) => Role::Responder { authorized: peers },
    };
    let psk = psk.map(read_psk).transpose()?;
    Ok(Some(SecureConfig { local, role, psk }))
}
