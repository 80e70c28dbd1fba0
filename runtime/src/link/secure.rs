//! The secure envelope (`PROTOCOL.md`, "Secure envelope"): every link packet sealed with
//! XChaCha20-Poly1305 under a pre-shared 256-bit key, replays refused by a sliding window.
//!
//! A wearer's pose is biometric data and drives whatever the receiver controls, so on a
//! network it travels sealed:
//!
//! ```text
//! offset  len  field
//!      0    2  magic "FE"
//!      2    1  envelope version (1)
//!      3    1  key id (which pre-shared key sealed it)
//!      4   16  boot id: the sender's start time (u64 LE, Unix ns) then 8 random bytes
//!     20    8  counter (u64 LE): 0 for the first packet of a boot, +1 per packet
//!     28    n  ciphertext of one whole `FM` packet (n = its length)
//!   28+n   16  Poly1305 tag
//! ```
//!
//! The 24-byte XChaCha nonce is `boot id || counter`: a boot never reuses a counter and
//! two boots share an id only if they start in the same nanosecond *and* draw the same 64
//! random bits, so a nonce never repeats under one key. The 28 header bytes are the
//! associated data: a flipped bit anywhere fails the tag.
//!
//! [`Opener`] (the receiver) decrypts first and books second: nothing unauthenticated can
//! move its state (a forged counter of `u64::MAX` is just a forgery). Then:
//! - same boot: a counter already seen within the last [`REPLAY_WINDOW`] is a replay, one
//!   older than the window is too old (WireGuard's sliding bitmap, RFC 6479);
//! - another boot: a boot the receiver retired is refused; a boot that started later than
//!   the current one is the sender restarting (the current one is retired, and the
//!   receiver's sequence statistics restart: [`Opened::new_boot`]); an earlier-started boot
//!   is refused while the current one is alive (heard from within
//!   [`Opener::boot_timeout_ns`]), so recorded traffic of an old session cannot displace
//!   the live one. A sender whose clock went back is accepted once the old boot has been
//!   silent that long.
//!
//! What it does not do: a receiver that has just started accepts the first authentic boot
//! it hears, so an attacker holding recorded traffic of an *earlier* session under the
//! same key can replay it until the live sender's next packet (a heartbeat at most 1 s
//! later) displaces it. Rotate keys (`f2m keygen`) when a key may have leaked; there is
//! no forward secrecy (no handshake), by design of a one-way link.
//!
//! Every drop is counted by reason in [`DropCounts`]. `no_std`; nothing allocates.

use chacha20poly1305::aead::{AeadInPlace, KeyInit};
use chacha20poly1305::{Tag, XChaCha20Poly1305, XNonce};

use super::wire::{MAGIC, MAX_PACKET_LEN};

/// The envelope's magic.
pub const SECURE_MAGIC: [u8; 2] = *b"FE";
/// The envelope version this module speaks.
pub const SECURE_VERSION: u8 = 1;
/// Header bytes (the associated data).
pub const SECURE_HEADER_LEN: usize = 28;
/// Poly1305 tag bytes.
pub const TAG_LEN: usize = 16;
/// Bytes the envelope adds to a packet.
pub const SECURE_OVERHEAD: usize = SECURE_HEADER_LEN + TAG_LEN;
/// The longest sealed packet.
pub const MAX_SEALED_LEN: usize = MAX_PACKET_LEN + SECURE_OVERHEAD;
/// Counters remembered behind the highest one seen.
pub const REPLAY_WINDOW: u64 = 1024;
/// A boot silent this long may be displaced by one that claims an earlier start.
pub const DEFAULT_BOOT_TIMEOUT_NS: u64 = 3_000_000_000;

const WORDS: usize = (REPLAY_WINDOW / 64) as usize;

/// A pre-shared link key and its id.
#[derive(Clone)]
pub struct LinkKey {
    pub id: u8,
    pub key: [u8; 32],
}

impl core::fmt::Debug for LinkKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "LinkKey {{ id: {}, key: <secret> }}", self.id)
    }
}

/// Why a key file's text was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum KeyParseError {
    #[error("expected the first line `f2m-link-key v1`")]
    Header,
    #[error("line {line}: expected `id = <0-255>`")]
    Id { line: usize },
    #[error("line {line}: expected `key = <64 hex digits>`")]
    Key { line: usize },
    #[error("line {line}: unknown entry, expected `id = ...` or `key = ...`")]
    Unknown { line: usize },
    #[error("missing `{0} = ...`")]
    Missing(&'static str),
    #[error("the key is all zeros (not a generated key)")]
    Zero,
}

impl LinkKey {
    /// Parses a key file's text:
    ///
    /// ```text
    /// f2m-link-key v1
    /// id = 1
    /// key = <64 hex digits>
    /// ```
    /// (`#` comments and blank lines allowed).
    pub fn parse(text: &str) -> Result<LinkKey, KeyParseError> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.split('#').next().unwrap_or("").trim()))
            .filter(|(_, l)| !l.is_empty());
        match lines.next() {
            Some((_, "f2m-link-key v1")) => {}
            _ => return Err(KeyParseError::Header),
        }
        let (mut id, mut key) = (None, None);
        for (line, l) in lines {
            let (k, v) = l.split_once('=').ok_or(KeyParseError::Unknown { line })?;
            match k.trim() {
                "id" => id = Some(v.trim().parse::<u8>().map_err(|_| KeyParseError::Id { line })?),
                "key" => {
                    let v = v.trim().as_bytes();
                    if v.len() != 64 {
                        return Err(KeyParseError::Key { line });
                    }
                    let mut out = [0u8; 32];
                    for (o, pair) in out.iter_mut().zip(v.chunks_exact(2)) {
                        let hi = hex_digit(pair[0]).ok_or(KeyParseError::Key { line })?;
                        let lo = hex_digit(pair[1]).ok_or(KeyParseError::Key { line })?;
                        *o = hi << 4 | lo;
                    }
                    key = Some(out);
                }
                _ => return Err(KeyParseError::Unknown { line }),
            }
        }
        let id = id.ok_or(KeyParseError::Missing("id"))?;
        let key = key.ok_or(KeyParseError::Missing("key"))?;
        if key == [0u8; 32] {
            return Err(KeyParseError::Zero);
        }
        Ok(LinkKey { id, key })
    }

    /// The key file's text (what [`LinkKey::parse`] reads).
    pub fn write_text(&self, out: &mut impl core::fmt::Write) -> core::fmt::Result {
        writeln!(out, "f2m-link-key v1")?;
        writeln!(out, "# pre-shared key of the Fish2Mesh joints link: keep it secret (mode 0600)")?;
        writeln!(out, "id = {}", self.id)?;
        write!(out, "key = ")?;
        for b in self.key {
            write!(out, "{b:02x}")?;
        }
        writeln!(out)
    }
}

fn hex_digit(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

/// The OS random source's error ([`BootId::generate`], [`LinkKey::generate`]).
#[cfg(feature = "std")]
pub type RandomError = getrandom::Error;

/// A sender's boot id: its start time (Unix ns) and 8 random bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BootId(pub [u8; 16]);

impl BootId {
    pub fn new(start_unix_ns: u64, random: [u8; 8]) -> BootId {
        let mut b = [0u8; 16];
        b[..8].copy_from_slice(&start_unix_ns.to_le_bytes());
        b[8..].copy_from_slice(&random);
        BootId(b)
    }
    /// A fresh id from the system clock and the OS random source.
    #[cfg(feature = "std")]
    pub fn generate() -> Result<BootId, RandomError> {
        let mut random = [0u8; 8];
        getrandom::fill(&mut random)?;
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        Ok(BootId::new(now, random))
    }
    pub fn start_unix_ns(&self) -> u64 {
        let mut t = [0u8; 8];
        t.copy_from_slice(&self.0[..8]);
        u64::from_le_bytes(t)
    }
}

/// Why a packet could not be sealed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SealError {
    #[error("secure envelope: packet of {len} bytes, expected at most {max}")]
    TooLong { len: usize, max: usize },
    #[error("secure envelope: output buffer of {len} bytes, expected at least {need}")]
    BufferTooSmall { len: usize, need: usize },
    #[error("secure envelope: the counter of this boot is exhausted")]
    Exhausted,
    #[error("secure envelope: encryption failed")]
    Crypto,
}

/// The sending end: one key, one boot, a counter that never repeats.
pub struct Sealer {
    cipher: XChaCha20Poly1305,
    key_id: u8,
    boot: BootId,
    counter: u64,
}

impl Sealer {
    pub fn new(key: &LinkKey, boot: BootId) -> Sealer {
        Sealer { cipher: XChaCha20Poly1305::new(&key.key.into()), key_id: key.id, boot, counter: 0 }
    }
    /// A sealer whose next counter is `counter`. Only for test vectors and for a sender
    /// that persisted its counter: a live sender starts at 0 with a fresh boot id, and
    /// two sealers with one boot id and overlapping counters reuse nonces.
    pub fn starting_at(key: &LinkKey, boot: BootId, counter: u64) -> Sealer {
        Sealer { counter, ..Sealer::new(key, boot) }
    }
    pub fn boot(&self) -> BootId {
        self.boot
    }
    /// The counter the next packet will carry.
    pub fn next_counter(&self) -> u64 {
        self.counter
    }

    /// Seals one whole `FM` packet into `out`; returns the sealed bytes. The counter
    /// advances on success only (a refused packet uses no nonce).
    pub fn seal<'a>(&mut self, packet: &[u8], out: &'a mut [u8]) -> Result<&'a [u8], SealError> {
        if packet.len() > MAX_PACKET_LEN {
            return Err(SealError::TooLong { len: packet.len(), max: MAX_PACKET_LEN });
        }
        let total = packet.len() + SECURE_OVERHEAD;
        if out.len() < total {
            return Err(SealError::BufferTooSmall { len: out.len(), need: total });
        }
        if self.counter == u64::MAX {
            return Err(SealError::Exhausted);
        }
        let counter = self.counter;
        let (header, rest) = out.split_at_mut(SECURE_HEADER_LEN);
        header[0..2].copy_from_slice(&SECURE_MAGIC);
        header[2] = SECURE_VERSION;
        header[3] = self.key_id;
        header[4..20].copy_from_slice(&self.boot.0);
        header[20..28].copy_from_slice(&counter.to_le_bytes());
        let (body, tail) = rest.split_at_mut(packet.len());
        body.copy_from_slice(packet);
        let nonce = nonce_of(&self.boot, counter);
        let tag = self
            .cipher
            .encrypt_in_place_detached(&nonce, header, body)
            .map_err(|_| SealError::Crypto)?;
        tail[..TAG_LEN].copy_from_slice(&tag);
        self.counter += 1;
        Ok(&out[..total])
    }
}

fn nonce_of(boot: &BootId, counter: u64) -> XNonce {
    let mut n = [0u8; 24];
    n[..16].copy_from_slice(&boot.0);
    n[16..].copy_from_slice(&counter.to_le_bytes());
    n.into()
}

/// Why a datagram was dropped by the [`Opener`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum Rejected {
    #[error("a plaintext `FM` packet where a sealed one is required")]
    Plaintext,
    #[error("not a secure envelope ({len} bytes; expected magic \"FE\", version 1, at least 44 bytes)")]
    Malformed { len: usize },
    #[error("sealed under key id {got}, this receiver holds key id {want}")]
    UnknownKey { got: u8, want: u8 },
    #[error("authentication failed (forged, corrupted or another key)")]
    Forged,
    #[error("replayed: counter {counter} of this boot was already accepted")]
    Replayed { counter: u64 },
    #[error("too old: counter {counter} is more than {window} behind the newest {newest}", window = REPLAY_WINDOW)]
    TooOld { counter: u64, newest: u64 },
    #[error("a boot this receiver already retired")]
    RetiredBoot,
    #[error("a boot that started before the live one, while the live one is still talking")]
    StaleBoot,
}

/// Drops by reason, and what was accepted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DropCounts {
    pub accepted: u64,
    pub boots: u64,
    pub plaintext: u64,
    pub malformed: u64,
    pub unknown_key: u64,
    pub forged: u64,
    pub replayed: u64,
    pub too_old: u64,
    pub retired_boot: u64,
    pub stale_boot: u64,
}

impl DropCounts {
    pub fn dropped(&self) -> u64 {
        self.plaintext
            + self.malformed
            + self.unknown_key
            + self.forged
            + self.replayed
            + self.too_old
            + self.retired_boot
            + self.stale_boot
    }
    fn count(&mut self, r: Rejected) {
        match r {
            Rejected::Plaintext => self.plaintext += 1,
            Rejected::Malformed { .. } => self.malformed += 1,
            Rejected::UnknownKey { .. } => self.unknown_key += 1,
            Rejected::Forged => self.forged += 1,
            Rejected::Replayed { .. } => self.replayed += 1,
            Rejected::TooOld { .. } => self.too_old += 1,
            Rejected::RetiredBoot => self.retired_boot += 1,
            Rejected::StaleBoot => self.stale_boot += 1,
        }
    }
}

/// A sliding bitmap of the [`REPLAY_WINDOW`] counters up to the newest accepted one.
#[derive(Debug, Clone)]
pub struct ReplayWindow {
    newest: Option<u64>,
    bits: [u64; WORDS],
}

impl Default for ReplayWindow {
    fn default() -> Self {
        ReplayWindow { newest: None, bits: [0; WORDS] }
    }
}

impl ReplayWindow {
    fn bit(&mut self, c: u64) -> (&mut u64, u64) {
        let i = c % REPLAY_WINDOW;
        (&mut self.bits[(i / 64) as usize], 1u64 << (i % 64))
    }

    /// Whether `counter` would be accepted (nothing changes).
    pub fn check(&self, counter: u64) -> Result<(), Rejected> {
        let Some(newest) = self.newest else { return Ok(()) };
        if counter > newest {
            return Ok(());
        }
        if newest - counter >= REPLAY_WINDOW {
            return Err(Rejected::TooOld { counter, newest });
        }
        let i = counter % REPLAY_WINDOW;
        if self.bits[(i / 64) as usize] & (1u64 << (i % 64)) != 0 {
            return Err(Rejected::Replayed { counter });
        }
        Ok(())
    }

    /// Marks `counter` seen (after [`check`](Self::check) passed and the packet
    /// authenticated).
    pub fn mark(&mut self, counter: u64) {
        match self.newest {
            Some(newest) if counter <= newest => {}
            Some(newest) => {
                // Clear the slots the window slides over (at most the whole window).
                let steps = (counter - newest).min(REPLAY_WINDOW);
                for k in 1..=steps {
                    let (w, m) = self.bit(newest + k);
                    *w &= !m;
                }
                self.newest = Some(counter);
            }
            None => {
                self.bits = [0; WORDS];
                self.newest = Some(counter);
            }
        }
        let (w, m) = self.bit(counter);
        *w |= m;
    }
}

struct Live {
    boot: BootId,
    window: ReplayWindow,
    last_heard_ns: u64,
}

/// What [`Opener::open`] gives back.
#[derive(Debug)]
pub struct Opened<'a> {
    /// The `FM` packet inside (check it with `Repr::from_bytes`, as any packet).
    pub packet: &'a [u8],
    pub boot: BootId,
    pub counter: u64,
    /// The first packet of a boot this receiver had not heard: the sender (re)started,
    /// so its sequence numbers start over.
    pub new_boot: bool,
}

const RETIRED: usize = 8;

/// The receiving end: authenticates, refuses replays and stale boots, counts drops.
pub struct Opener {
    cipher: XChaCha20Poly1305,
    key_id: u8,
    live: Option<Live>,
    retired: heapless::Deque<BootId, RETIRED>,
    /// How long the live boot must be silent before an earlier-started boot may take over.
    pub boot_timeout_ns: u64,
    counts: DropCounts,
}

impl Opener {
    pub fn new(key: &LinkKey) -> Opener {
        Opener {
            cipher: XChaCha20Poly1305::new(&key.key.into()),
            key_id: key.id,
            live: None,
            retired: heapless::Deque::new(),
            boot_timeout_ns: DEFAULT_BOOT_TIMEOUT_NS,
            counts: DropCounts::default(),
        }
    }

    pub fn counts(&self) -> &DropCounts {
        &self.counts
    }

    /// The boot currently accepted, if any.
    pub fn live_boot(&self) -> Option<BootId> {
        self.live.as_ref().map(|l| l.boot)
    }

    /// Opens one datagram (or frame) into `out` (at least [`MAX_PACKET_LEN`] bytes).
    /// `now_ns` is the receiver's monotonic clock. Every refusal is counted.
    pub fn open<'a>(&mut self, sealed: &[u8], out: &'a mut [u8], now_ns: u64) -> Result<Opened<'a>, Rejected> {
        let r = self.open_inner(sealed, out, now_ns);
        match &r {
            Ok(o) => {
                self.counts.accepted += 1;
                if o.new_boot {
                    self.counts.boots += 1;
                }
            }
            Err(e) => self.counts.count(*e),
        }
        r
    }

    fn open_inner<'a>(&mut self, sealed: &[u8], out: &'a mut [u8], now_ns: u64) -> Result<Opened<'a>, Rejected> {
        let len = sealed.len();
        if len >= 2 && sealed[..2] == MAGIC {
            return Err(Rejected::Plaintext);
        }
        if len < SECURE_OVERHEAD || len > MAX_SEALED_LEN || sealed[..2] != SECURE_MAGIC || sealed[2] != SECURE_VERSION {
            return Err(Rejected::Malformed { len });
        }
        if sealed[3] != self.key_id {
            return Err(Rejected::UnknownKey { got: sealed[3], want: self.key_id });
        }
        let (header, rest) = sealed.split_at(SECURE_HEADER_LEN);
        let (body, tag) = rest.split_at(rest.len() - TAG_LEN);
        let mut boot = [0u8; 16];
        boot.copy_from_slice(&header[4..20]);
        let boot = BootId(boot);
        let mut c = [0u8; 8];
        c.copy_from_slice(&header[20..28]);
        let counter = u64::from_le_bytes(c);
        let Some(plain) = out.get_mut(..body.len()) else {
            return Err(Rejected::Malformed { len });
        };
        // Cheap refusals that need no crypto come first, but only those that cannot be
        // used to push the state: a replay of the live boot is refused before decrypting.
        if let Some(live) = &self.live {
            if live.boot == boot {
                live.window.check(counter)?;
            } else if self.retired.iter().any(|b| *b == boot) {
                return Err(Rejected::RetiredBoot);
            }
        }
        plain.copy_from_slice(body);
        let nonce = nonce_of(&boot, counter);
        let tag = Tag::from_slice(tag);
        if self.cipher.decrypt_in_place_detached(&nonce, header, plain, tag).is_err() {
            plain.fill(0);
            return Err(Rejected::Forged);
        }
        // Authentic from here on: book it.
        let mut new_boot = false;
        match &mut self.live {
            Some(live) if live.boot == boot => {
                live.window.mark(counter);
                live.last_heard_ns = now_ns;
            }
            Some(live) => {
                let later = boot.start_unix_ns() > live.boot.start_unix_ns();
                let silent = now_ns.saturating_sub(live.last_heard_ns) >= self.boot_timeout_ns;
                if !(later || silent) {
                    plain.fill(0);
                    return Err(Rejected::StaleBoot);
                }
                if self.retired.is_full() {
                    self.retired.pop_front();
                }
                let _ = self.retired.push_back(live.boot);
                let mut window = ReplayWindow::default();
                window.mark(counter);
                *live = Live { boot, window, last_heard_ns: now_ns };
                new_boot = true;
            }
            None => {
                let mut window = ReplayWindow::default();
                window.mark(counter);
                self.live = Some(Live { boot, window, last_heard_ns: now_ns });
                new_boot = true;
            }
        }
        Ok(Opened { packet: &*plain, boot, counter, new_boot })
    }
}

/// Key files on disk (`std`): read with an owner-only permission check, written
/// owner-only and never over an existing file.
#[cfg(feature = "std")]
pub mod keyfile {
    use super::{KeyParseError, LinkKey};
    use std::path::{Path, PathBuf};

    /// A key file is a few lines; anything bigger is not one.
    pub const MAX_KEY_FILE_LEN: u64 = 4096;

    #[derive(Debug, thiserror::Error)]
    #[non_exhaustive]
    pub enum KeyFileError {
        #[error("{}: cannot read the link key file: {source}", path.display())]
        Read { path: PathBuf, source: std::io::Error },
        #[error("{}: {len} bytes, a link key file has at most {max}", path.display(), max = MAX_KEY_FILE_LEN)]
        TooLarge { path: PathBuf, len: u64 },
        #[error("{}: mode {mode:04o} lets group or others read the link key, expected 0600 (chmod 600 {})", path.display(), path.display())]
        Permissions { path: PathBuf, mode: u32 },
        #[error("{}: not a link key file: {source}", path.display())]
        Parse { path: PathBuf, source: KeyParseError },
        #[error("{}: cannot write the link key file: {source}", path.display())]
        Write { path: PathBuf, source: std::io::Error },
        #[error("the OS random source failed: {0}")]
        Random(getrandom::Error),
    }

    /// A new random key with id `id`.
    pub fn generate(id: u8) -> Result<LinkKey, KeyFileError> {
        let mut key = [0u8; 32];
        getrandom::fill(&mut key).map_err(KeyFileError::Random)?;
        Ok(LinkKey { id, key })
    }

    /// Reads `path`, refusing a file that group or others may read (Unix).
    pub fn load(path: &Path) -> Result<LinkKey, KeyFileError> {
        let read = |source| KeyFileError::Read { path: path.to_owned(), source };
        let meta = std::fs::metadata(path).map_err(read)?;
        if meta.len() > MAX_KEY_FILE_LEN {
            return Err(KeyFileError::TooLarge { path: path.to_owned(), len: meta.len() });
        }
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = meta.permissions().mode() & 0o7777;
            if mode & 0o077 != 0 {
                return Err(KeyFileError::Permissions { path: path.to_owned(), mode });
            }
        }
        let text = std::fs::read_to_string(path).map_err(read)?;
        LinkKey::parse(&text).map_err(|source| KeyFileError::Parse { path: path.to_owned(), source })
    }

    /// Writes `key` to a new file `path` (mode 0600); an existing file is never replaced.
    pub fn write(path: &Path, key: &LinkKey) -> Result<(), KeyFileError> {
        use std::io::Write as _;
        let mut text = String::new();
        let _ = key.write_text(&mut text);
        let mut o = std::fs::OpenOptions::new();
        o.write(true).create_new(true);
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt;
            o.mode(0o600);
        }
        let write = |source| KeyFileError::Write { path: path.to_owned(), source };
        let mut f = o.open(path).map_err(write)?;
        f.write_all(text.as_bytes()).map_err(write)?;
        f.sync_all().map_err(write)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(id: u8) -> LinkKey {
        let mut k = [0u8; 32];
        for (i, b) in k.iter_mut().enumerate() {
            *b = (i as u8).wrapping_mul(37).wrapping_add(id);
        }
        LinkKey { id, key: k }
    }

    /// 64 bytes that start like an `FM` packet (the envelope does not parse them).
    fn packet(fill: u8) -> [u8; 64] {
        let mut p = [fill; 64];
        p[0] = b'F';
        p[1] = b'M';
        p
    }

    #[test]
    fn seal_open_roundtrip_and_tamper() {
        let k = key(3);
        let mut s = Sealer::new(&k, BootId::new(10, [1; 8]));
        let mut o = Opener::new(&k);
        let p = packet(7);
        let mut buf = [0u8; MAX_SEALED_LEN];
        let sealed = s.seal(&p, &mut buf).unwrap();
        assert_eq!(sealed.len(), 64 + SECURE_OVERHEAD);
        assert_ne!(&sealed[SECURE_HEADER_LEN..SECURE_HEADER_LEN + 64], &p[..]);
        let mut copy = [0u8; MAX_SEALED_LEN];
        let n = sealed.len();
        copy[..n].copy_from_slice(sealed);
        let mut out = [0u8; MAX_PACKET_LEN];
        let opened = o.open(&copy[..n], &mut out, 0).unwrap();
        assert_eq!(opened.packet, &p[..]);
        assert!(opened.new_boot);
        // Every single-bit flip is refused, and none moves the state.
        for i in 0..n {
            for bit in 0..8 {
                let mut t = copy;
                t[i] ^= 1 << bit;
                assert!(o.open(&t[..n], &mut out, 0).is_err(), "flip at byte {i} bit {bit} accepted");
            }
        }
        assert_eq!(o.counts().accepted, 1);
        // The genuine packet again: a replay.
        assert_eq!(o.open(&copy[..n], &mut out, 0).unwrap_err(), Rejected::Replayed { counter: 0 });
    }

    #[test]
    fn window_slides_and_refuses_old() {
        let mut w = ReplayWindow::default();
        w.mark(5);
        assert!(w.check(5).is_err());
        assert!(w.check(4).is_ok());
        w.mark(5 + REPLAY_WINDOW + 3);
        assert!(matches!(w.check(5), Err(Rejected::TooOld { .. })));
        assert!(w.check(5 + REPLAY_WINDOW).is_ok());
        w.mark(5 + REPLAY_WINDOW);
        assert!(w.check(5 + REPLAY_WINDOW).is_err());
        // A jump far ahead clears everything it passes.
        w.mark(u64::MAX - 1);
        assert!(w.check(u64::MAX - 2).is_ok());
        assert!(w.check(u64::MAX - 1).is_err());
    }

    #[test]
    fn boots_order_and_retire() {
        let k = key(1);
        let mut old = Sealer::new(&k, BootId::new(100, [2; 8]));
        let mut new = Sealer::new(&k, BootId::new(200, [3; 8]));
        let mut o = Opener::new(&k);
        let p = packet(9);
        let (mut b1, mut b2, mut out) = ([0u8; MAX_SEALED_LEN], [0u8; MAX_SEALED_LEN], [0u8; MAX_PACKET_LEN]);
        let a = old.seal(&p, &mut b1).unwrap().to_vec();
        let b = new.seal(&p, &mut b2).unwrap().to_vec();
        assert!(o.open(&b, &mut out, 0).unwrap().new_boot);
        // An earlier boot while the live one talks: refused.
        assert_eq!(o.open(&a, &mut out, 1).unwrap_err(), Rejected::StaleBoot);
        // After the live one fell silent, it may take over (clock went back)...
        assert!(o.open(&a, &mut out, DEFAULT_BOOT_TIMEOUT_NS + 1).unwrap().new_boot);
        // ...and the displaced boot is retired for good.
        let b2 = new.seal(&p, &mut b2).unwrap().to_vec();
        assert_eq!(o.open(&b2, &mut out, DEFAULT_BOOT_TIMEOUT_NS + 2).unwrap_err(), Rejected::RetiredBoot);
        // Other key id, plaintext, garbage.
        let mut ko = Opener::new(&key(2));
        assert!(matches!(ko.open(&b, &mut out, 0), Err(Rejected::UnknownKey { got: 1, want: 2 })));
        assert_eq!(o.open(&p, &mut out, 0).unwrap_err(), Rejected::Plaintext);
        assert!(matches!(o.open(&[0u8; 10], &mut out, 0), Err(Rejected::Malformed { len: 10 })));
        let c = o.counts();
        assert_eq!((c.stale_boot, c.retired_boot, c.plaintext, c.malformed, c.boots), (1, 1, 1, 1, 2));
    }

    #[test]
    fn key_text_roundtrip_and_errors() {
        let k = key(42);
        let mut s = heapless::String::<256>::new();
        k.write_text(&mut s).unwrap();
        let back = LinkKey::parse(&s).unwrap();
        assert_eq!((back.id, back.key), (k.id, k.key));
        assert_eq!(LinkKey::parse("nope").unwrap_err(), KeyParseError::Header);
        assert_eq!(LinkKey::parse("f2m-link-key v1\nid = 1\nkey = 12\n").unwrap_err(), KeyParseError::Key { line: 3 });
        assert_eq!(LinkKey::parse("f2m-link-key v1\nid = 300\n").unwrap_err(), KeyParseError::Id { line: 2 });
        assert_eq!(LinkKey::parse("f2m-link-key v1\nid = 1\n").unwrap_err(), KeyParseError::Missing("key"));
        let zero = "f2m-link-key v1\nid = 1\nkey = 0000000000000000000000000000000000000000000000000000000000000000\n";
        assert_eq!(LinkKey::parse(zero).unwrap_err(), KeyParseError::Zero);
    }
}
