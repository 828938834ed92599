//! `steadyhand keygen --out NAME`: a static key pair for authenticated sessions — the private
//! key in `NAME` (mode 0600), the public key in `NAME.pub` (give it to the peer, who passes it
//! as `--peer-key NAME.pub`).

use std::path::PathBuf;

use clap::Args;
use steadyhand::transport::keys::{public_key_path, write_key_pair};
use steadyhand::transport::secure::to_hex;

#[derive(Debug, Args)]
pub struct KeygenArgs {
    /// Where the private key goes; the public key goes to the same name plus `.pub`.
    #[arg(long, value_name = "NAME")]
    out: PathBuf,
}

pub fn run(args: KeygenArgs) -> Result<(), Box<dyn std::error::Error>> {
    let keys = write_key_pair(&args.out)?;
    println!(
        "private key {} (mode 0600), public key {}: {}",
        args.out.display(),
        public_key_path(&args.out).display(),
        to_hex(&keys.public)
    );
    Ok(())
}
