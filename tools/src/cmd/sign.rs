//! `f2m sign-keygen`, `f2m sign`, `f2m verify`: detached Ed25519 signatures over the
//! artefacts the headset trusts (model graph, tables, body blob, daemon config;
//! `f2m_runtime::signing`, `docs/signing.md`). `fish2meshd --trust <key.pub>` refuses
//! anything unsigned or changed.

use std::path::PathBuf;

use anyhow::{bail, Result};
use f2m_runtime::signing;

#[derive(clap::Args)]
pub struct KeygenArgs {
    /// Path stem of the new key pair: writes STEM.secret (mode 0600) and STEM.pub.
    #[arg(long, value_name = "STEM")]
    out: PathBuf,
}

#[derive(clap::Args)]
pub struct SignArgs {
    /// The secret key (`f2m sign-keygen`).
    #[arg(long, value_name = "FILE")]
    key: PathBuf,
    /// Files to sign; each gets FILE.sig next to it.
    #[arg(required = true)]
    files: Vec<PathBuf>,
}

#[derive(clap::Args)]
pub struct VerifyArgs {
    /// The trusted public key.
    #[arg(long, value_name = "FILE")]
    trust: PathBuf,
    /// Files to verify against their FILE.sig.
    #[arg(required = true)]
    files: Vec<PathBuf>,
}

pub fn keygen(a: KeygenArgs) -> Result<()> {
    let (secret, public) = signing::generate(&a.out)?;
    let pk = signing::load_public(&public)?;
    println!("wrote {} (secret, mode 0600) and {} (key {})", secret.display(), public.display(), signing::key_id(&pk));
    Ok(())
}

pub fn sign(a: SignArgs) -> Result<()> {
    let sk = signing::load_secret(&a.key)?;
    for f in &a.files {
        let sig = signing::sign(f, &sk)?;
        println!("signed {} -> {}", f.display(), sig.display());
    }
    Ok(())
}

pub fn verify(a: VerifyArgs) -> Result<()> {
    let pk = signing::load_public(&a.trust)?;
    let mut bad = 0;
    for f in &a.files {
        match signing::verify(f, &pk) {
            Ok(()) => println!("ok {} (key {})", f.display(), signing::key_id(&pk)),
            Err(e) => {
                eprintln!("REFUSED {e}");
                bad += 1;
            }
        }
    }
    if bad > 0 {
        bail!("{bad} of {} files refused", a.files.len());
    }
    Ok(())
}
