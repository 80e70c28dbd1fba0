//! Signed artefacts: detached Ed25519 signatures over the files the device trusts (the
//! model graph, the remap and EPE tables, the body blob, the daemon configuration), in
//! the manner of minisign / signify.
//!
//! A signature lives next to its file as `<file>.sig`:
//!
//! ```text
//! f2m-signature v1
//! file = edge_f32.onnx
//! sha512 = <128 hex digits: SHA-512 of the file's bytes>
//! key = <16 hex digits: the first 8 bytes of the signing public key>
//! signature = <128 hex digits>
//! ```
//!
//! The Ed25519 signature is over `"f2m-artefact-v1\0" || file name || "\0" || SHA-512(file)`:
//! the file's *name* is signed with its bytes, so a signed table cannot be passed off as
//! a signed model. The file is hashed in a streaming pass (bounded memory for any size).
//! Key files: `f2m-sign-secret v1` / `f2m-sign-public v1` then `key = <64 hex>` (the
//! 32-byte seed, mode 0600, or the public key). `f2m sign-keygen`, `f2m sign`,
//! `f2m verify`; `fish2meshd --trust <public key>` refuses anything unsigned or
//! mismatched before it is used.

use std::io::Read;
use std::path::{Path, PathBuf};

pub use ed25519_dalek::{SigningKey, VerifyingKey};
use ed25519_dalek::{Signature, Signer, Verifier};
use sha2::{Digest, Sha512};

const DOMAIN: &[u8] = b"f2m-artefact-v1\0";
/// A signature or key file is a few lines.
const MAX_TEXT_LEN: u64 = 4096;

/// Why an artefact or a key was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SignError {
    #[error("{}: cannot read: {source}", path.display())]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{}: cannot write: {source}", path.display())]
    Write { path: PathBuf, source: std::io::Error },
    #[error("{}: not signed: no signature file {} (sign it with `f2m sign`)", path.display(), sig.display())]
    Unsigned { path: PathBuf, sig: PathBuf },
    #[error("{}: {what}", path.display())]
    Format { path: PathBuf, what: String },
    #[error("{}: signed for file `{signed}`, not `{actual}` (a signature copied from another artefact)", path.display())]
    WrongFile { path: PathBuf, signed: String, actual: String },
    #[error("{}: signed by key {signed}, the trusted key is {trusted}", path.display())]
    WrongKey { path: PathBuf, signed: String, trusted: String },
    #[error("{}: the file was changed after it was signed (SHA-512 differs from {})", path.display(), sig.display())]
    Tampered { path: PathBuf, sig: PathBuf },
    #[error("{}: the signature does not verify under the trusted key", path.display())]
    BadSignature { path: PathBuf },
    #[error("{}: mode {mode:04o} lets group or others read the signing key, expected 0600", path.display())]
    Permissions { path: PathBuf, mode: u32 },
    #[error("the OS random source failed: {0}")]
    Random(getrandom::Error),
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex<const N: usize>(s: &str) -> Option<[u8; N]> {
    let s = s.trim().as_bytes();
    if s.len() != 2 * N {
        return None;
    }
    let mut out = [0u8; N];
    for (o, pair) in out.iter_mut().zip(s.chunks_exact(2)) {
        let d = |c: u8| (c as char).to_digit(16).map(|v| v as u8);
        *o = d(pair[0])? << 4 | d(pair[1])?;
    }
    Some(out)
}

fn read_text(path: &Path) -> Result<String, SignError> {
    let read = |source| SignError::Read { path: path.to_owned(), source };
    let meta = std::fs::metadata(path).map_err(read)?;
    if meta.len() > MAX_TEXT_LEN {
        return Err(SignError::Format { path: path.to_owned(), what: format!("{} bytes, expected at most {MAX_TEXT_LEN}", meta.len()) });
    }
    std::fs::read_to_string(path).map_err(read)
}

/// `key = value` lines after a header line.
fn fields(path: &Path, text: &str, header: &str) -> Result<Vec<(String, String)>, SignError> {
    let fmt = |what: String| SignError::Format { path: path.to_owned(), what };
    let mut lines = text.lines().map(|l| l.split('#').next().unwrap_or("").trim()).filter(|l| !l.is_empty());
    if lines.next() != Some(header) {
        return Err(fmt(format!("expected the first line `{header}`")));
    }
    lines
        .map(|l| {
            l.split_once('=')
                .map(|(k, v)| (k.trim().to_owned(), v.trim().to_owned()))
                .ok_or_else(|| fmt(format!("line `{l}`: expected `key = value`")))
        })
        .collect()
}

fn field<'a>(path: &Path, f: &'a [(String, String)], name: &str) -> Result<&'a str, SignError> {
    f.iter()
        .find(|(k, _)| k == name)
        .map(|(_, v)| v.as_str())
        .ok_or_else(|| SignError::Format { path: path.to_owned(), what: format!("missing `{name} = ...`") })
}

/// The first 8 bytes of a public key, as signatures and messages name it.
pub fn key_id(key: &VerifyingKey) -> String {
    hex(&key.as_bytes()[..8])
}

/// Reads a public key file (`f2m-sign-public v1`).
pub fn load_public(path: &Path) -> Result<VerifyingKey, SignError> {
    let text = read_text(path)?;
    let f = fields(path, &text, "f2m-sign-public v1")?;
    let bytes = unhex::<32>(field(path, &f, "key")?)
        .ok_or_else(|| SignError::Format { path: path.to_owned(), what: "key: expected 64 hex digits".into() })?;
    VerifyingKey::from_bytes(&bytes)
        .map_err(|_| SignError::Format { path: path.to_owned(), what: "key: not an Ed25519 public key".into() })
}

/// Reads a secret key file (`f2m-sign-secret v1`, owner-only on Unix).
pub fn load_secret(path: &Path) -> Result<SigningKey, SignError> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let meta = std::fs::metadata(path).map_err(|source| SignError::Read { path: path.to_owned(), source })?;
        let mode = meta.permissions().mode() & 0o7777;
        if mode & 0o077 != 0 {
            return Err(SignError::Permissions { path: path.to_owned(), mode });
        }
    }
    let text = read_text(path)?;
    let f = fields(path, &text, "f2m-sign-secret v1")?;
    let seed = unhex::<32>(field(path, &f, "key")?)
        .ok_or_else(|| SignError::Format { path: path.to_owned(), what: "key: expected 64 hex digits".into() })?;
    Ok(SigningKey::from_bytes(&seed))
}

fn write_new(path: &Path, text: &str, mode: u32) -> Result<(), SignError> {
    use std::io::Write as _;
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        o.mode(mode);
    }
    let _ = mode;
    let w = |source| SignError::Write { path: path.to_owned(), source };
    let mut f = o.open(path).map_err(w)?;
    f.write_all(text.as_bytes()).map_err(w)?;
    f.sync_all().map_err(w)
}

/// A new key pair: `<stem>.secret` (mode 0600) and `<stem>.pub`; existing files are
/// never replaced.
pub fn generate(stem: &Path) -> Result<(PathBuf, PathBuf), SignError> {
    let mut seed = [0u8; 32];
    getrandom::fill(&mut seed).map_err(SignError::Random)?;
    let sk = SigningKey::from_bytes(&seed);
    let secret = stem.with_extension("secret");
    let public = stem.with_extension("pub");
    write_new(&secret, &format!("f2m-sign-secret v1\n# Ed25519 seed: keep it secret\nkey = {}\n", hex(&seed)), 0o600)?;
    write_new(&public, &format!("f2m-sign-public v1\nkey = {}\n", hex(sk.verifying_key().as_bytes())), 0o644)?;
    Ok((secret, public))
}

/// The signature file of `path`.
pub fn sig_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".sig");
    PathBuf::from(s)
}

fn file_name(path: &Path) -> Result<String, SignError> {
    path.file_name()
        .and_then(|n| n.to_str())
        .map(str::to_owned)
        .ok_or_else(|| SignError::Format { path: path.to_owned(), what: "expected a file name in UTF-8".into() })
}

fn sha512_file(path: &Path) -> Result<[u8; 64], SignError> {
    let read = |source| SignError::Read { path: path.to_owned(), source };
    let mut f = std::fs::File::open(path).map_err(read)?;
    let mut h = Sha512::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf).map_err(read)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().into())
}

fn message(name: &str, digest: &[u8; 64]) -> Vec<u8> {
    let mut m = Vec::with_capacity(DOMAIN.len() + name.len() + 1 + 64);
    m.extend_from_slice(DOMAIN);
    m.extend_from_slice(name.as_bytes());
    m.push(0);
    m.extend_from_slice(digest);
    m
}

/// Signs `path`, writing (replacing) `<path>.sig`. Returns the signature file.
pub fn sign(path: &Path, key: &SigningKey) -> Result<PathBuf, SignError> {
    let name = file_name(path)?;
    let digest = sha512_file(path)?;
    let sig = key.sign(&message(&name, &digest));
    let text = format!(
        "f2m-signature v1\nfile = {name}\nsha512 = {}\nkey = {}\nsignature = {}\n",
        hex(&digest),
        key_id(&key.verifying_key()),
        hex(&sig.to_bytes())
    );
    let out = sig_path(path);
    let tmp = sig_path(&out);
    std::fs::write(&tmp, text).map_err(|source| SignError::Write { path: tmp.clone(), source })?;
    std::fs::rename(&tmp, &out).map_err(|source| SignError::Write { path: out.clone(), source })?;
    Ok(out)
}

/// Verifies `path` against `<path>.sig` under `trusted`: the file name, the digest of
/// its bytes, the signing key and the signature must all match.
pub fn verify(path: &Path, trusted: &VerifyingKey) -> Result<(), SignError> {
    let sig = sig_path(path);
    if !sig.exists() {
        return Err(SignError::Unsigned { path: path.to_owned(), sig });
    }
    let text = read_text(&sig)?;
    let f = fields(&sig, &text, "f2m-signature v1")?;
    let name = file_name(path)?;
    let signed = field(&sig, &f, "file")?;
    if signed != name {
        return Err(SignError::WrongFile { path: path.to_owned(), signed: signed.to_owned(), actual: name });
    }
    let kid = field(&sig, &f, "key")?;
    if kid != key_id(trusted) {
        return Err(SignError::WrongKey { path: path.to_owned(), signed: kid.to_owned(), trusted: key_id(trusted) });
    }
    let want = unhex::<64>(field(&sig, &f, "sha512")?)
        .ok_or_else(|| SignError::Format { path: sig.clone(), what: "sha512: expected 128 hex digits".into() })?;
    let s = unhex::<64>(field(&sig, &f, "signature")?)
        .ok_or_else(|| SignError::Format { path: sig.clone(), what: "signature: expected 128 hex digits".into() })?;
    let digest = sha512_file(path)?;
    if digest != want {
        return Err(SignError::Tampered { path: path.to_owned(), sig });
    }
    trusted
        .verify(&message(&name, &digest), &Signature::from_bytes(&s))
        .map_err(|_| SignError::BadSignature { path: path.to_owned() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sign_verify_and_every_refusal() {
        let dir = std::env::temp_dir().join(format!("f2m-signing-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (secret, public) = generate(&dir.join("k")).unwrap();
        assert!(generate(&dir.join("k")).is_err(), "never replaces a key");
        let sk = load_secret(&secret).unwrap();
        let pk = load_public(&public).unwrap();
        let a = dir.join("model.onnx");
        std::fs::write(&a, b"weights").unwrap();
        assert!(matches!(verify(&a, &pk), Err(SignError::Unsigned { .. })));
        sign(&a, &sk).unwrap();
        verify(&a, &pk).unwrap();
        // Tampered bytes.
        std::fs::write(&a, b"weightz").unwrap();
        assert!(matches!(verify(&a, &pk), Err(SignError::Tampered { .. })));
        // Tampered bytes with the digest in the .sig rewritten: the signature fails.
        let text = std::fs::read_to_string(sig_path(&a)).unwrap();
        let new_digest = hex(&sha512_file(&a).unwrap());
        let forged: String = text
            .lines()
            .map(|l| if l.starts_with("sha512") { format!("sha512 = {new_digest}") } else { l.to_owned() })
            .collect::<Vec<_>>()
            .join("\n");
        std::fs::write(sig_path(&a), forged).unwrap();
        assert!(matches!(verify(&a, &pk), Err(SignError::BadSignature { .. })));
        // A signature moved to another file name.
        std::fs::write(&a, b"weights").unwrap();
        sign(&a, &sk).unwrap();
        let b = dir.join("remap.f2mt");
        std::fs::write(&b, b"weights").unwrap();
        std::fs::copy(sig_path(&a), sig_path(&b)).unwrap();
        assert!(matches!(verify(&b, &pk), Err(SignError::WrongFile { .. })));
        // Another key.
        let (_, other) = generate(&dir.join("other")).unwrap();
        assert!(matches!(verify(&a, &load_public(&other).unwrap()), Err(SignError::WrongKey { .. })));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
