//! Key files as `steadyhand keygen` writes them and the nodes read them: private key mode
//! 0600, public key beside it, a readable-by-others private key refused, nothing overwritten.

use std::path::PathBuf;

use steadyhand_transport::keys::{
    public_key_path, read_private_key, read_public_key, write_key_pair,
};
use steadyhand_transport::secure::to_hex;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("steadyhand-keys-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn a_written_key_pair_reads_back_and_the_public_key_follows_from_the_private_one() {
    let dir = scratch("pair");
    let path = dir.join("device");
    let keys = write_key_pair(&path).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "the private key is its owner's alone");
    }
    let read = read_private_key(&path).unwrap();
    assert_eq!(read, keys);
    let pub_path = public_key_path(&path);
    assert_eq!(pub_path, dir.join("device.pub"));
    assert_eq!(read_public_key(pub_path.to_str().unwrap()).unwrap(), keys.public);
    assert_eq!(read_public_key(&to_hex(&keys.public)).unwrap(), keys.public, "or in hex");
    let e = write_key_pair(&path).unwrap_err();
    assert!(e.ends_with("exists; remove it first (keys are never overwritten)"), "{e}");
}

#[cfg(unix)]
#[test]
fn a_private_key_others_can_read_is_refused() {
    use std::os::unix::fs::PermissionsExt;
    let dir = scratch("mode");
    let path = dir.join("ve");
    write_key_pair(&path).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    let e = read_private_key(&path).unwrap_err();
    assert!(e.starts_with("refusing to read private key"), "{e}");
    assert!(e.contains("mode 0644 lets others read it (chmod 600"), "{e}");
}

#[test]
fn bad_key_text_is_a_one_line_error() {
    let e = read_public_key("not-a-file-nor-a-key").unwrap_err();
    assert!(e.contains("no such file, and not a key: a key is 64 hex digits"), "{e}");
    let dir = scratch("bad");
    let path = dir.join("short.pub");
    std::fs::write(&path, "abcd\n").unwrap();
    let e = read_public_key(path.to_str().unwrap()).unwrap_err();
    assert!(e.contains("a key is 64 hex digits"), "{e}");
    assert!(!e.contains('\n'));
}

#[test]
fn an_authorised_keys_file_takes_one_key_a_line_with_comments_and_names_a_bad_line() {
    use steadyhand_transport::keys::read_authorized_keys;
    let dir = scratch("authorized");
    let (a, b) = (write_key_pair(&dir.join("a")).unwrap(), write_key_pair(&dir.join("b")).unwrap());
    let file = dir.join("devices");
    let text = format!(
        "# the gloves of the lab\n\n{} alice's glove\n  {}\n",
        to_hex(&a.public),
        to_hex(&b.public)
    );
    std::fs::write(&file, text).unwrap();
    assert_eq!(read_authorized_keys(&file).unwrap(), vec![a.public, b.public]);

    std::fs::write(&file, format!("{}\nnot-a-key\n", to_hex(&a.public))).unwrap();
    let e = read_authorized_keys(&file).unwrap_err();
    assert!(e.contains("line 2") && e.contains("hex digits"), "{e}");
    std::fs::write(&file, "# nobody\n").unwrap();
    let e = read_authorized_keys(&file).unwrap_err();
    assert!(e.ends_with("no key in the file"), "{e}");
}

#[test]
fn without_keys_udp_is_refused_unless_insecure_and_keys_with_insecure_are_a_mistake() {
    use steadyhand_transport::keys::{KeyError, KeyField, KeyOptions, Protection};
    let none = KeyOptions::default();
    let e = none.security(true, false).unwrap_err();
    assert_eq!((e.clone(), e.field()), (KeyError::NoKeys, KeyField::Key));
    // Each caller names the options its own way; the error names none of them.
    let flags = |f: KeyField| match f {
        KeyField::Key => "--key",
        KeyField::PeerKey => "--peer-key",
        KeyField::AuthorizedKeys => "--authorized-keys",
        KeyField::Psk => "--psk",
        KeyField::Insecure => "--insecure",
    };
    let text = e.describe(&flags, "`keygen`");
    assert!(text.starts_with("UDP sessions are authenticated: give --key (this node"), "{text}");
    assert!(
        text.contains("make pairs with `keygen`") && text.ends_with("or --insecure for clear text")
    );
    assert!(!e.to_string().contains("--"), "plain names: {e}");
    assert_eq!(none.protection(false), Protection::Authenticated);

    let insecure = KeyOptions { insecure: true, ..KeyOptions::default() };
    assert!(insecure.security(true, false).unwrap().is_none());
    assert_eq!(insecure.protection(false).name(), "insecure");
    assert_eq!(insecure.protection(true).name(), "local", "iceoryx2 is local whatever is said");

    let dir = scratch("options");
    write_key_pair(&dir.join("ve")).unwrap();
    let both = KeyOptions { key: Some(dir.join("ve")), insecure: true, ..KeyOptions::default() };
    let e = both.security(false, false).unwrap_err();
    assert_eq!(e.field(), KeyField::Insecure);
    assert!(e.describe(&flags, "").starts_with("--insecure: clear text takes no keys"), "{e}");
    let keyed = KeyOptions { insecure: false, ..both };
    let e = keyed.security(false, true).unwrap_err();
    assert!(e.to_string().contains("iceoryx2 stays on this machine"), "{e}");
    let device = KeyOptions { authorized_keys: Some(dir.join("ve.pub")), ..keyed.clone() };
    let e = device.security(true, false).unwrap_err();
    assert_eq!(e.field(), KeyField::AuthorizedKeys);
    assert!(e.describe(&flags, "").starts_with("--authorized-keys is the VE's"), "{e}");
}

#[test]
fn a_key_of_zeros_and_a_node_named_as_its_own_peer_are_refused() {
    use steadyhand_transport::keys::{KeyField, KeyOptions};
    let zeros = "0".repeat(64);
    let e = read_public_key(&zeros).unwrap_err();
    assert!(e.ends_with("a key of all zeros is a placeholder, not a key"), "{e}");

    let dir = scratch("self");
    let ve = dir.join("ve");
    write_key_pair(&ve).unwrap();
    let own = |peer: PathBuf| KeyOptions {
        key: Some(ve.clone()),
        peer_keys: vec![peer.display().to_string()],
        ..KeyOptions::default()
    };
    let e = own(public_key_path(&ve)).security(false, false).unwrap_err();
    assert_eq!(e.field(), KeyField::PeerKey);
    let e = e.to_string();
    assert!(e.ends_with("that is this node's own public key, not its peer's"), "{e}");
    assert!(e.starts_with("peer_key "), "{e}");
    // The private key file itself given as the peer's key (`ve`, not `ve.pub`).
    let e = own(ve.clone()).security(true, false).unwrap_err().to_string();
    assert!(
        e.ends_with("that is this node's private key (key); give the peer's public key"),
        "{e}"
    );
    // Through the VE's list of devices too.
    let list = dir.join("devices");
    std::fs::write(&list, std::fs::read_to_string(public_key_path(&ve)).unwrap()).unwrap();
    let listed =
        KeyOptions { key: Some(ve.clone()), authorized_keys: Some(list), ..KeyOptions::default() };
    let e = listed.security(false, false).unwrap_err();
    assert_eq!(e.field(), KeyField::AuthorizedKeys);
    let e = e.to_string();
    assert!(e.starts_with("authorized_keys: that is this node's own public key"), "{e}");
}

#[test]
fn a_directory_given_as_a_key_is_named_as_one_and_no_chmod_is_advised() {
    let dir = scratch("dir");
    let e = read_private_key(&dir).unwrap_err();
    assert_eq!(e, format!("private key {} is a directory, not a key file", dir.display()));
}
