//! `f2m keygen`: a new pre-shared key for the sealed joints link (`PROTOCOL.md`, "Secure
//! envelope"), written owner-only (mode 0600) to a new file; an existing file is never
//! replaced. Give the same file to `fish2meshd --key` and `f2m receive --key`.

use std::path::PathBuf;

use anyhow::Result;
use f2m_runtime::link::secure::keyfile;

#[derive(clap::Args)]
pub struct Args {
    /// The key file to create (must not exist).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Key id carried in every sealed packet (0-255), so a receiver can tell which key a
    /// packet claims before trying it; give a rotated key a new id.
    #[arg(long, default_value_t = 1)]
    id: u8,
}

pub fn run(a: Args) -> Result<()> {
    let key = keyfile::generate(a.id)?;
    keyfile::write(&a.out, &key)?;
    println!("wrote link key id {} to {} (mode 0600)", key.id, a.out.display());
    Ok(())
}
