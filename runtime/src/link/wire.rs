//! The link packet: a checked view [`Packet`] over bytes and the parsed value [`Repr`].
//!
//! Contract (`PROTOCOL.md` has the byte tables): little-endian; a 20-byte header
//! (magic `"FM"`, version, kind, flags, total length, sequence, `ts_emit_ns`), a body
//! fixed by kind and flags, and a CRC-32/ISO-HDLC of every byte before it as the last
//! four bytes. A packet is exactly `length` bytes: shorter is `Truncated`, longer is
//! `Trailing`. Parsing order is fixed so that errors are stable: length and structure
//! ([`Packet::check_len`]: magic, version, flags and length for the kind), then the CRC,
//! then the kind (a CRC-valid packet of an unknown kind is [`DecodeError::BadKind`], which
//! a receiver may count apart: it comes from a newer sender), then the values (finite,
//! confidence in `0..=1`, known state, reserved bytes zero).
//!
//! After `Packet::new_checked` succeeds, no accessor can panic; accessors never panic
//! anyway (out-of-range reads give zeros, out-of-range writes are dropped), so a packet
//! made with `new_unchecked` over a short buffer reads as garbage, not as a crash. An
//! accessor of one kind used on a packet of another kind reads that kind's bytes.
//!
//! The encoding is canonical: `Repr::parse` accepts a byte string only if `Repr::emit`
//! of the result gives back the same bytes (the fuzz target checks this).

use core::fmt;

/// The first two bytes of every packet.
pub const MAGIC: [u8; 2] = *b"FM";
/// The protocol version this code reads and writes (`PROTOCOL.md`, "Versioning").
pub const VERSION: u8 = 2;
/// Joints per pose: the 24 SMPL joints ([`crate::smpl::NUM_JOINTS`], the one constant).
pub use crate::smpl::NUM_JOINTS;
/// [`NUM_JOINTS`] under the link's older name (the fuzz targets use it).
pub use crate::smpl::NUM_JOINTS as JOINT_COUNT;
/// Shape coefficients per pose when [`FLAG_BETAS`] is set ([`crate::smpl::NUM_BETAS`]).
pub use crate::smpl::NUM_BETAS as BETA_COUNT;
/// Pose flag: 24 rotations (unit quaternions `x, y, z, w`) follow the joints.
pub const FLAG_ROTATIONS: u16 = 1 << 0;
/// Pose flag: 10 betas follow the joints (and the rotations, when present).
pub const FLAG_BETAS: u16 = 1 << 1;
/// Pose flag: the joints are root-relative (pelvis at the origin, head-frame axes, no
/// translation): the model gives no position, e.g. the official Fish2Mesh checkpoint,
/// whose `pred_cam` is not a translation in the camera frame. Does not change the length.
pub const FLAG_ROOT_RELATIVE: u16 = 1 << 2;
/// Pose flag: a `u32` mask of the joints whose projection falls inside the camera image
/// (bit `j` for joint `j`, bits 24..31 zero) follows everything else (4 more bytes;
/// bit 2 is [`FLAG_ROOT_RELATIVE`], which does not change the length).
pub const FLAG_IN_VIEW: u16 = 1 << 3;
/// The `confidence` a pose carries when the sender has no estimate (a graph without the
/// `joints_aux` output): not a probability, and the only value outside `0..=1` allowed.
pub const CONFIDENCE_UNKNOWN: f32 = -1.0;
/// The bits of the in-view mask that may be set: one per joint.
pub const IN_VIEW_MASK_BITS: u32 = (1 << NUM_JOINTS) - 1;

/// Byte offsets. Ranges are `start..end`; single bytes are `usize`.
mod field {
    use core::ops::Range;
    pub type Field = Range<usize>;

    pub const MAGIC: Field = 0..2;
    pub const VERSION: usize = 2;
    pub const KIND: usize = 3;
    pub const FLAGS: Field = 4..6;
    pub const LENGTH: Field = 6..8;
    pub const SEQUENCE: Field = 8..12;
    pub const TS_EMIT_NS: Field = 12..20;
    pub const HEADER_LEN: usize = 20;
    pub const CRC_LEN: usize = 4;

    // Pose.
    pub const TS_CAPTURE_NS: Field = 20..28;
    pub const CONFIDENCE: Field = 28..32;
    pub const JOINTS: usize = 32;
    pub const JOINT_LEN: usize = 12;
    /// End of the joints; rotations (if flagged) start here, then betas (if flagged).
    pub const POSE_FIXED_END: usize = JOINTS + super::NUM_JOINTS * JOINT_LEN;
    pub const ROTATION_LEN: usize = 16;
    pub const ROTATIONS_LEN: usize = super::NUM_JOINTS * ROTATION_LEN;
    pub const BETAS_LEN: usize = super::BETA_COUNT * 4;
    pub const IN_VIEW_LEN: usize = 4;

    // Heartbeat and status share the capture counter.
    pub const FRAMES_CAPTURED: Field = 20..24;
    // Heartbeat.
    pub const FRAMES_DROPPED: Field = 24..28;
    pub const UPTIME_NS: Field = 28..36;
    pub const HEARTBEAT_END: usize = 36;
    // Status.
    pub const DROPPED_STALE: Field = 24..28;
    pub const DROPPED_CORRUPT: Field = 28..32;
    pub const CAMERA_REOPENS: Field = 32..36;
    pub const STATE: usize = 36;
    pub const RESERVED: usize = 37;
    pub const CODE: Field = 38..40;
    pub const STATUS_END: usize = 40;
}

/// The shortest packet any kind (known or future) may have: a header and a CRC.
pub const MIN_PACKET_LEN: usize = field::HEADER_LEN + field::CRC_LEN;
/// The longest packet: a pose with rotations and betas. Size receive buffers with it.
pub const MAX_PACKET_LEN: usize = packet_len(Kind::Pose, FLAG_ROTATIONS | FLAG_BETAS | FLAG_IN_VIEW);

const _: () = assert!(MAX_PACKET_LEN == 752);
const _: () = assert!(MAX_PACKET_LEN <= u16::MAX as usize);
const _: () = assert!(packet_len(Kind::Pose, 0) == 324);
const _: () = assert!(packet_len(Kind::Heartbeat, 0) == 40);
const _: () = assert!(packet_len(Kind::Status, 0) == 44);
// Each kind/flags combination has its own length (but for FLAG_ROOT_RELATIVE, which
// changes no layout), so a flipped kind or layout flag bit is always a length error,
// never a silently different layout.
const _: () = assert!(packet_len(Kind::Pose, FLAG_ROTATIONS) != packet_len(Kind::Pose, FLAG_BETAS));
const _: () = {
    // All eight combinations of the three length-changing pose flags differ.
    let mut a = 0u16;
    while a < 8 {
        let mut b = a + 1;
        while b < 8 {
            let fa = (a & 3) | ((a & 4) << 1);
            let fb = (b & 3) | ((b & 4) << 1);
            assert!(packet_len(Kind::Pose, fa) != packet_len(Kind::Pose, fb));
            b += 1;
        }
        a += 1;
    }
};

use crate::checksum::CRC32;

/// The packet kinds of this version.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Kind {
    /// 24 joints (and optionally rotations and betas) of one frame.
    Pose = 1,
    /// Sent periodically while running, whether or not there are poses.
    Heartbeat = 2,
    /// Sent when the tracking state changes (and periodically while not tracking).
    Status = 3,
}

impl Kind {
    /// The kind with wire value `raw`, if this version knows it.
    pub const fn from_u8(raw: u8) -> Option<Kind> {
        match raw {
            1 => Some(Kind::Pose),
            2 => Some(Kind::Heartbeat),
            3 => Some(Kind::Status),
            _ => None,
        }
    }

    /// The flag bits this kind may set; every other bit must be zero.
    pub const fn allowed_flags(self) -> u16 {
        match self {
            Kind::Pose => FLAG_ROTATIONS | FLAG_BETAS | FLAG_ROOT_RELATIVE | FLAG_IN_VIEW,
            Kind::Heartbeat | Kind::Status => 0,
        }
    }
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Kind::Pose => "pose",
            Kind::Heartbeat => "heartbeat",
            Kind::Status => "status",
        })
    }
}

/// The total length in bytes (header, body, CRC) of a packet of `kind` with `flags`.
/// Bits not allowed for the kind are ignored here ([`Packet::check_len`] rejects them).
pub const fn packet_len(kind: Kind, flags: u16) -> usize {
    let body_end = match kind {
        Kind::Pose => {
            let mut end = field::POSE_FIXED_END;
            if flags & FLAG_ROTATIONS != 0 {
                end += field::ROTATIONS_LEN;
            }
            if flags & FLAG_BETAS != 0 {
                end += field::BETAS_LEN;
            }
            if flags & FLAG_IN_VIEW != 0 {
                end += field::IN_VIEW_LEN;
            }
            end
        }
        Kind::Heartbeat => field::HEARTBEAT_END,
        Kind::Status => field::STATUS_END,
    };
    body_end + field::CRC_LEN
}

/// Why bytes are not a valid packet. Messages name the field and the expected value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// Fewer bytes than the header, or than the packet's own `length` field.
    #[error("link packet: {got} bytes, expected at least {needed} (truncated)")]
    Truncated { needed: usize, got: usize },
    /// The first two bytes are not `"FM"`.
    #[error("link packet: field `magic` is {found:02x?}, expected {expected:02x?} (\"FM\")", expected = MAGIC)]
    BadMagic { found: [u8; 2] },
    /// A protocol version this code does not read.
    #[error("link packet: field `version` is {found}, expected {expected}")]
    BadVersion { found: u8, expected: u8 },
    /// A kind this version does not know. When the CRC was checked first (as
    /// [`Repr::parse`] does), the packet is well formed and comes from a newer sender.
    #[error(
        "link packet: field `kind` is {found}, expected 1 (pose), 2 (heartbeat) or 3 (status)"
    )]
    BadKind { found: u8 },
    /// Flag bits set that the kind does not define.
    #[error("link packet: field `flags` is {found:#06x} for a {kind} packet, expected only bits {allowed:#06x}")]
    BadFlags {
        kind: Kind,
        found: u16,
        allowed: u16,
    },
    /// The `length` field disagrees with what the kind and flags imply.
    #[error("link packet: field `length` is {found}, expected {expected} for this kind and flags")]
    BadLength { found: usize, expected: usize },
    /// More bytes than the packet's `length` field (one packet per datagram or frame).
    #[error(
        "link packet: {got} bytes, expected exactly {length} (field `length`): trailing bytes"
    )]
    Trailing { length: usize, got: usize },
    /// The stored CRC-32 is not that of the bytes before it.
    #[error("link packet: field `crc32` is {stored:#010x}, expected {computed:#010x} (CRC-32/ISO-HDLC of bytes 0..length-4)")]
    Checksum { stored: u32, computed: u32 },
    /// A NaN or infinite float.
    #[error("link packet: field `{field}`[{index}] is not finite, expected a finite f32")]
    NonFinite { field: &'static str, index: usize },
    /// A value outside its documented range.
    #[error("link packet: field `{field}` is out of range, expected {expected}")]
    OutOfRange {
        field: &'static str,
        expected: &'static str,
    },
}

/// Reads `N` bytes at `at`; zeros when out of range (never panics).
fn read_array<const N: usize>(buf: &[u8], at: usize) -> [u8; N] {
    let mut out = [0u8; N];
    if let Some(src) = at.checked_add(N).and_then(|end| buf.get(at..end)) {
        out.copy_from_slice(src);
    }
    out
}

/// Writes `src` at `at`; does nothing when out of range (never panics).
fn write_bytes(buf: &mut [u8], at: usize, src: &[u8]) {
    if let Some(dst) = at
        .checked_add(src.len())
        .and_then(|end| buf.get_mut(at..end))
    {
        dst.copy_from_slice(src);
    }
}

fn read_u8(buf: &[u8], at: usize) -> u8 {
    buf.get(at).copied().unwrap_or(0)
}
fn read_u16(buf: &[u8], at: usize) -> u16 {
    u16::from_le_bytes(read_array(buf, at))
}
fn read_u32(buf: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(read_array(buf, at))
}
fn read_u64(buf: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(read_array(buf, at))
}
fn read_f32(buf: &[u8], at: usize) -> f32 {
    f32::from_le_bytes(read_array(buf, at))
}

/// A read/write view of a link packet over a buffer `T` (`&[u8]`, `&mut [u8]`, arrays).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Packet<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Packet<T> {
    /// Wraps `buffer` without checks (for emitting into a fresh buffer).
    pub const fn new_unchecked(buffer: T) -> Packet<T> {
        Packet { buffer }
    }

    /// Wraps `buffer` and runs [`Packet::check_len`].
    pub fn new_checked(buffer: T) -> Result<Packet<T>, DecodeError> {
        let packet = Packet::new_unchecked(buffer);
        packet.check_len()?;
        Ok(packet)
    }

    /// Checks the structure: the header is there, magic and version match, the flags
    /// are allowed for a known kind, `length` is the one the kind and flags imply (for a
    /// kind this version does not know: within `MIN_PACKET_LEN..=MAX_PACKET_LEN`, else
    /// `BadKind`), and the buffer holds exactly `length` bytes. Does not check the CRC.
    pub fn check_len(&self) -> Result<(), DecodeError> {
        let got = self.buffer.as_ref().len();
        if got < field::HEADER_LEN {
            return Err(DecodeError::Truncated {
                needed: field::HEADER_LEN,
                got,
            });
        }
        let magic = self.magic();
        if magic != MAGIC {
            return Err(DecodeError::BadMagic { found: magic });
        }
        if self.version() != VERSION {
            return Err(DecodeError::BadVersion {
                found: self.version(),
                expected: VERSION,
            });
        }
        let length = usize::from(self.length());
        match self.kind() {
            Some(kind) => {
                let allowed = kind.allowed_flags();
                if self.flags() & !allowed != 0 {
                    return Err(DecodeError::BadFlags {
                        kind,
                        found: self.flags(),
                        allowed,
                    });
                }
                let expected = packet_len(kind, self.flags());
                if length != expected {
                    return Err(DecodeError::BadLength {
                        found: length,
                        expected,
                    });
                }
            }
            None if !(MIN_PACKET_LEN..=MAX_PACKET_LEN).contains(&length) => {
                return Err(DecodeError::BadKind {
                    found: self.kind_raw(),
                });
            }
            None => {}
        }
        if got < length {
            return Err(DecodeError::Truncated {
                needed: length,
                got,
            });
        }
        if got > length {
            return Err(DecodeError::Trailing { length, got });
        }
        Ok(())
    }

    /// The underlying buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    fn buf(&self) -> &[u8] {
        self.buffer.as_ref()
    }

    /// Bytes `0..2`; [`MAGIC`] in a valid packet.
    pub fn magic(&self) -> [u8; 2] {
        read_array(self.buf(), field::MAGIC.start)
    }
    /// Byte 2.
    pub fn version(&self) -> u8 {
        read_u8(self.buf(), field::VERSION)
    }
    /// Byte 3, as sent.
    pub fn kind_raw(&self) -> u8 {
        read_u8(self.buf(), field::KIND)
    }
    /// Byte 3, if a kind this version knows.
    pub fn kind(&self) -> Option<Kind> {
        Kind::from_u8(self.kind_raw())
    }
    /// Bytes `4..6`.
    pub fn flags(&self) -> u16 {
        read_u16(self.buf(), field::FLAGS.start)
    }
    /// Bytes `6..8`: the total packet length, CRC included.
    pub fn length(&self) -> u16 {
        read_u16(self.buf(), field::LENGTH.start)
    }
    /// Bytes `8..12`: one counter per sender over all kinds (`PROTOCOL.md`, "Sequence").
    pub fn sequence(&self) -> u32 {
        read_u32(self.buf(), field::SEQUENCE.start)
    }
    /// Bytes `12..20`: when the sender emitted the packet (sender's `CLOCK_MONOTONIC`).
    pub fn ts_emit_ns(&self) -> u64 {
        read_u64(self.buf(), field::TS_EMIT_NS.start)
    }

    /// Pose: when the frame was captured (the V4L2 buffer timestamp, `CLOCK_MONOTONIC`).
    pub fn ts_capture_ns(&self) -> u64 {
        read_u64(self.buf(), field::TS_CAPTURE_NS.start)
    }
    /// Pose: the confidence estimate in `0..=1`, or [`CONFIDENCE_UNKNOWN`].
    pub fn confidence(&self) -> f32 {
        read_f32(self.buf(), field::CONFIDENCE.start)
    }
    /// Pose: joint `index` (`0..24`, SMPL order) in the head frame, metres.
    pub fn joint_in_head_m(&self, index: usize) -> Option<[f32; 3]> {
        if index >= NUM_JOINTS {
            return None;
        }
        let at = field::JOINTS + index * field::JOINT_LEN;
        let buf = self.buf();
        Some([
            read_f32(buf, at),
            read_f32(buf, at + 4),
            read_f32(buf, at + 8),
        ])
    }
    /// Pose: rotation `index` as a quaternion `[x, y, z, w]`, when [`FLAG_ROTATIONS`] is set.
    pub fn rotation(&self, index: usize) -> Option<[f32; 4]> {
        if self.flags() & FLAG_ROTATIONS == 0 || index >= NUM_JOINTS {
            return None;
        }
        let at = field::POSE_FIXED_END + index * field::ROTATION_LEN;
        let buf = self.buf();
        Some([
            read_f32(buf, at),
            read_f32(buf, at + 4),
            read_f32(buf, at + 8),
            read_f32(buf, at + 12),
        ])
    }
    /// Pose: beta `index` (`0..10`), when [`FLAG_BETAS`] is set.
    pub fn beta(&self, index: usize) -> Option<f32> {
        if self.flags() & FLAG_BETAS == 0 || index >= BETA_COUNT {
            return None;
        }
        Some(read_f32(self.buf(), self.betas_offset() + index * 4))
    }
    /// Pose: the in-view mask (bit `j`: joint `j` projects inside the image), when
    /// [`FLAG_IN_VIEW`] is set.
    pub fn in_view_mask(&self) -> Option<u32> {
        if self.flags() & FLAG_IN_VIEW == 0 {
            return None;
        }
        Some(read_u32(self.buf(), self.in_view_offset()))
    }
    fn in_view_offset(&self) -> usize {
        let betas = if self.flags() & FLAG_BETAS != 0 { field::BETAS_LEN } else { 0 };
        self.betas_offset() + betas
    }
    fn betas_offset(&self) -> usize {
        let rotations = if self.flags() & FLAG_ROTATIONS != 0 {
            field::ROTATIONS_LEN
        } else {
            0
        };
        field::POSE_FIXED_END + rotations
    }

    /// Heartbeat and status: frames captured since start.
    pub fn frames_captured(&self) -> u32 {
        read_u32(self.buf(), field::FRAMES_CAPTURED.start)
    }
    /// Heartbeat: frames captured but not turned into a pose (any reason) since start.
    pub fn frames_dropped(&self) -> u32 {
        read_u32(self.buf(), field::FRAMES_DROPPED.start)
    }
    /// Heartbeat: time since the sender started, nanoseconds.
    pub fn uptime_ns(&self) -> u64 {
        read_u64(self.buf(), field::UPTIME_NS.start)
    }
    /// Status: frames dropped because a newer one was waiting (latest-frame scheduling).
    pub fn dropped_stale(&self) -> u32 {
        read_u32(self.buf(), field::DROPPED_STALE.start)
    }
    /// Status: frames dropped because the camera delivered a broken buffer.
    pub fn dropped_corrupt(&self) -> u32 {
        read_u32(self.buf(), field::DROPPED_CORRUPT.start)
    }
    /// Status: how often the camera was closed and opened again.
    pub fn camera_reopens(&self) -> u32 {
        read_u32(self.buf(), field::CAMERA_REOPENS.start)
    }
    /// Status: the tracking state, raw (see [`TrackingState`]).
    pub fn state_raw(&self) -> u8 {
        read_u8(self.buf(), field::STATE)
    }
    /// Status: must be zero.
    pub fn reserved(&self) -> u8 {
        read_u8(self.buf(), field::RESERVED)
    }
    /// Status: an error code (0 when none; `PROTOCOL.md` lists them).
    pub fn code(&self) -> u16 {
        read_u16(self.buf(), field::CODE.start)
    }

    /// The CRC stored in the last four bytes (as given by `length`).
    pub fn stored_crc(&self) -> u32 {
        read_u32(self.buf(), self.crc_offset())
    }
    /// The CRC-32/ISO-HDLC of bytes `0..length-4`.
    pub fn computed_crc(&self) -> u32 {
        let end = self.crc_offset().min(self.buf().len());
        CRC32.checksum(self.buf().get(..end).unwrap_or(&[]))
    }
    /// `Ok` when the stored CRC matches the bytes before it.
    pub fn check_crc(&self) -> Result<(), DecodeError> {
        let (stored, computed) = (self.stored_crc(), self.computed_crc());
        if stored == computed {
            Ok(())
        } else {
            Err(DecodeError::Checksum { stored, computed })
        }
    }
    fn crc_offset(&self) -> usize {
        usize::from(self.length()).saturating_sub(field::CRC_LEN)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Packet<T> {
    fn buf_mut(&mut self) -> &mut [u8] {
        self.buffer.as_mut()
    }
    pub fn set_magic(&mut self, magic: [u8; 2]) {
        write_bytes(self.buf_mut(), field::MAGIC.start, &magic);
    }
    pub fn set_version(&mut self, version: u8) {
        write_bytes(self.buf_mut(), field::VERSION, &[version]);
    }
    pub fn set_kind_raw(&mut self, kind: u8) {
        write_bytes(self.buf_mut(), field::KIND, &[kind]);
    }
    pub fn set_flags(&mut self, flags: u16) {
        write_bytes(self.buf_mut(), field::FLAGS.start, &flags.to_le_bytes());
    }
    pub fn set_length(&mut self, length: u16) {
        write_bytes(self.buf_mut(), field::LENGTH.start, &length.to_le_bytes());
    }
    pub fn set_sequence(&mut self, sequence: u32) {
        write_bytes(
            self.buf_mut(),
            field::SEQUENCE.start,
            &sequence.to_le_bytes(),
        );
    }
    pub fn set_ts_emit_ns(&mut self, ts_ns: u64) {
        write_bytes(
            self.buf_mut(),
            field::TS_EMIT_NS.start,
            &ts_ns.to_le_bytes(),
        );
    }
    pub fn set_ts_capture_ns(&mut self, ts_ns: u64) {
        write_bytes(
            self.buf_mut(),
            field::TS_CAPTURE_NS.start,
            &ts_ns.to_le_bytes(),
        );
    }
    pub fn set_confidence(&mut self, confidence: f32) {
        write_bytes(
            self.buf_mut(),
            field::CONFIDENCE.start,
            &confidence.to_le_bytes(),
        );
    }
    /// Does nothing for `index >= 24`.
    pub fn set_joint_in_head_m(&mut self, index: usize, xyz_m: [f32; 3]) {
        if index < NUM_JOINTS {
            let at = field::JOINTS + index * field::JOINT_LEN;
            for (k, c) in xyz_m.iter().enumerate() {
                write_bytes(self.buf_mut(), at + 4 * k, &c.to_le_bytes());
            }
        }
    }
    /// Writes where rotation `index` lives; set [`FLAG_ROTATIONS`] first. Does nothing
    /// for `index >= 24`.
    pub fn set_rotation(&mut self, index: usize, xyzw: [f32; 4]) {
        if index < NUM_JOINTS {
            let at = field::POSE_FIXED_END + index * field::ROTATION_LEN;
            for (k, c) in xyzw.iter().enumerate() {
                write_bytes(self.buf_mut(), at + 4 * k, &c.to_le_bytes());
            }
        }
    }
    /// Writes where beta `index` lives given the current flags; set the flags first.
    /// Does nothing for `index >= 10`.
    pub fn set_beta(&mut self, index: usize, beta: f32) {
        if index < BETA_COUNT {
            let at = self.betas_offset() + index * 4;
            write_bytes(self.buf_mut(), at, &beta.to_le_bytes());
        }
    }
    /// Writes where the in-view mask lives given the current flags; set the flags first.
    pub fn set_in_view_mask(&mut self, mask: u32) {
        let at = self.in_view_offset();
        write_bytes(self.buf_mut(), at, &mask.to_le_bytes());
    }
    pub fn set_frames_captured(&mut self, n: u32) {
        write_bytes(
            self.buf_mut(),
            field::FRAMES_CAPTURED.start,
            &n.to_le_bytes(),
        );
    }
    pub fn set_frames_dropped(&mut self, n: u32) {
        write_bytes(
            self.buf_mut(),
            field::FRAMES_DROPPED.start,
            &n.to_le_bytes(),
        );
    }
    pub fn set_uptime_ns(&mut self, uptime_ns: u64) {
        write_bytes(
            self.buf_mut(),
            field::UPTIME_NS.start,
            &uptime_ns.to_le_bytes(),
        );
    }
    pub fn set_dropped_stale(&mut self, n: u32) {
        write_bytes(self.buf_mut(), field::DROPPED_STALE.start, &n.to_le_bytes());
    }
    pub fn set_dropped_corrupt(&mut self, n: u32) {
        write_bytes(
            self.buf_mut(),
            field::DROPPED_CORRUPT.start,
            &n.to_le_bytes(),
        );
    }
    pub fn set_camera_reopens(&mut self, n: u32) {
        write_bytes(
            self.buf_mut(),
            field::CAMERA_REOPENS.start,
            &n.to_le_bytes(),
        );
    }
    pub fn set_state_raw(&mut self, state: u8) {
        write_bytes(self.buf_mut(), field::STATE, &[state]);
    }
    pub fn set_reserved(&mut self, reserved: u8) {
        write_bytes(self.buf_mut(), field::RESERVED, &[reserved]);
    }
    pub fn set_code(&mut self, code: u16) {
        write_bytes(self.buf_mut(), field::CODE.start, &code.to_le_bytes());
    }
    /// Computes the CRC over bytes `0..length-4` and stores it; set `length` first.
    pub fn fill_crc(&mut self) {
        let crc = self.computed_crc();
        let at = self.crc_offset();
        write_bytes(self.buf_mut(), at, &crc.to_le_bytes());
    }
}

/// The sender's tracking state, carried by [`Status`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum TrackingState {
    /// Frames arrive and poses go out.
    Tracking = 0,
    /// The camera is gone (unplugged, failed to open); the sender keeps retrying.
    NoCamera = 1,
    /// Another failure; `code` says which.
    Error = 2,
}

impl TrackingState {
    pub const fn from_u8(raw: u8) -> Option<TrackingState> {
        match raw {
            0 => Some(TrackingState::Tracking),
            1 => Some(TrackingState::NoCamera),
            2 => Some(TrackingState::Error),
            _ => None,
        }
    }
}

/// A pose of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkPose {
    /// The frame's capture time: the V4L2 buffer timestamp, sender's `CLOCK_MONOTONIC`.
    pub ts_capture_ns: u64,
    /// An estimate in `0..=1` that falls as the pose's error grows (`PROTOCOL.md`,
    /// "Confidence"), or [`CONFIDENCE_UNKNOWN`] when the sender has none.
    pub confidence: f32,
    /// The 24 SMPL joints (SMPL order) in the head frame, metres.
    pub joints_in_head_m: [[f32; 3]; NUM_JOINTS],
    /// SMPL rotations as unit quaternions `[x, y, z, w]`: joint 0 the body's global
    /// orientation in the head frame, joints 1..24 relative to their SMPL parent.
    pub rotations: Option<[[f32; 4]; NUM_JOINTS]>,
    /// SMPL shape coefficients.
    pub betas: Option<[f32; BETA_COUNT]>,
    /// [`FLAG_ROOT_RELATIVE`]: the joints are relative to the pelvis, not positioned.
    pub root_relative: bool,
    /// Bit `j` set: joint `j` projects inside the camera image (bits 24..31 zero).
    pub in_view_mask: Option<u32>,
}

/// Liveness and counters, sent periodically.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heartbeat {
    pub frames_captured: u32,
    pub frames_dropped: u32,
    pub uptime_ns: u64,
}

/// Tracking state and pipeline counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Status {
    pub state: TrackingState,
    /// 0 when none; `PROTOCOL.md` lists the codes.
    pub code: u16,
    pub frames_captured: u32,
    pub dropped_stale: u32,
    pub dropped_corrupt: u32,
    pub camera_reopens: u32,
}

/// The body of a packet, by kind.
// A pose is ~1 KiB and the others ~30 bytes: boxing is not an option without a heap, and a
// `Repr` lives on the stack once per packet, so the size difference is accepted.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    Pose(LinkPose),
    Heartbeat(Heartbeat),
    Status(Status),
}

impl Message {
    pub const fn kind(&self) -> Kind {
        match self {
            Message::Pose(_) => Kind::Pose,
            Message::Heartbeat(_) => Kind::Heartbeat,
            Message::Status(_) => Kind::Status,
        }
    }
    /// The flags this message is sent with.
    pub const fn flags(&self) -> u16 {
        match self {
            Message::Pose(p) => {
                (if p.rotations.is_some() {
                    FLAG_ROTATIONS
                } else {
                    0
                }) | (if p.betas.is_some() { FLAG_BETAS } else { 0 })
                    | (if p.root_relative { FLAG_ROOT_RELATIVE } else { 0 })
                    | (if p.in_view_mask.is_some() { FLAG_IN_VIEW } else { 0 })
            }
            Message::Heartbeat(_) | Message::Status(_) => 0,
        }
    }
}

/// A parsed packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Repr {
    pub sequence: u32,
    /// When the sender emitted the packet, sender's `CLOCK_MONOTONIC`.
    pub ts_emit_ns: u64,
    pub message: Message,
}

impl Repr {
    /// Parses a packet: structure, CRC, kind, values (in that order; see the module docs).
    pub fn parse<T: AsRef<[u8]>>(packet: &Packet<T>) -> Result<Repr, DecodeError> {
        packet.check_len()?;
        packet.check_crc()?;
        let kind = packet.kind().ok_or(DecodeError::BadKind {
            found: packet.kind_raw(),
        })?;
        let message = match kind {
            Kind::Pose => {
                let mut joints_in_head_m = [[0.0; 3]; NUM_JOINTS];
                for (i, joint) in joints_in_head_m.iter_mut().enumerate() {
                    *joint = packet.joint_in_head_m(i).unwrap_or_default();
                }
                let rotations = (packet.flags() & FLAG_ROTATIONS != 0).then(|| {
                    let mut rotations = [[0.0; 4]; NUM_JOINTS];
                    for (i, q) in rotations.iter_mut().enumerate() {
                        *q = packet.rotation(i).unwrap_or_default();
                    }
                    rotations
                });
                let betas = (packet.flags() & FLAG_BETAS != 0).then(|| {
                    let mut betas = [0.0; BETA_COUNT];
                    for (i, b) in betas.iter_mut().enumerate() {
                        *b = packet.beta(i).unwrap_or_default();
                    }
                    betas
                });
                Message::Pose(LinkPose {
                    ts_capture_ns: packet.ts_capture_ns(),
                    confidence: packet.confidence(),
                    joints_in_head_m,
                    rotations,
                    betas,
                    root_relative: packet.flags() & FLAG_ROOT_RELATIVE != 0,
                    in_view_mask: packet.in_view_mask(),
                })
            }
            Kind::Heartbeat => Message::Heartbeat(Heartbeat {
                frames_captured: packet.frames_captured(),
                frames_dropped: packet.frames_dropped(),
                uptime_ns: packet.uptime_ns(),
            }),
            Kind::Status => {
                if packet.reserved() != 0 {
                    return Err(DecodeError::OutOfRange {
                        field: "reserved",
                        expected: "0",
                    });
                }
                let state =
                    TrackingState::from_u8(packet.state_raw()).ok_or(DecodeError::OutOfRange {
                        field: "state",
                        expected: "0 (tracking), 1 (no camera) or 2 (error)",
                    })?;
                Message::Status(Status {
                    state,
                    code: packet.code(),
                    frames_captured: packet.frames_captured(),
                    dropped_stale: packet.dropped_stale(),
                    dropped_corrupt: packet.dropped_corrupt(),
                    camera_reopens: packet.camera_reopens(),
                })
            }
        };
        let repr = Repr {
            sequence: packet.sequence(),
            ts_emit_ns: packet.ts_emit_ns(),
            message,
        };
        repr.check_values()?;
        Ok(repr)
    }

    /// `Packet::new_checked` and `parse` in one call.
    pub fn from_bytes(bytes: &[u8]) -> Result<Repr, DecodeError> {
        Repr::parse(&Packet::new_checked(bytes)?)
    }

    /// The value checks of `parse` (floats finite, confidence in `0..=1`). Senders run
    /// them before emitting, so that a diverged model is reported at the source instead
    /// of as a corrupt packet at the receiver.
    pub fn check_values(&self) -> Result<(), DecodeError> {
        let Message::Pose(pose) = &self.message else {
            return Ok(());
        };
        check_finite("joints_in_head_m", pose.joints_in_head_m.iter().flatten())?;
        if !pose.confidence.is_finite() {
            return Err(DecodeError::NonFinite {
                field: "confidence",
                index: 0,
            });
        }
        if !(0.0..=1.0).contains(&pose.confidence) && pose.confidence != CONFIDENCE_UNKNOWN {
            return Err(DecodeError::OutOfRange {
                field: "confidence",
                expected: "0..=1, or -1 (unknown)",
            });
        }
        if pose.in_view_mask.is_some_and(|m| m & !IN_VIEW_MASK_BITS != 0) {
            return Err(DecodeError::OutOfRange {
                field: "in_view_mask",
                expected: "bits 0..=23 only",
            });
        }
        if let Some(rotations) = &pose.rotations {
            check_finite("rotations", rotations.iter().flatten())?;
        }
        if let Some(betas) = &pose.betas {
            check_finite("betas", betas.iter())?;
        }
        Ok(())
    }

    /// The packet length this value emits.
    pub const fn buffer_len(&self) -> usize {
        packet_len(self.message.kind(), self.message.flags())
    }

    /// Writes the packet into `packet`, whose buffer must hold at least
    /// [`Repr::buffer_len`] bytes (bytes past it are left alone; in a shorter buffer the
    /// writes that do not fit are dropped and the result does not parse). Does not run
    /// [`Repr::check_values`].
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut Packet<T>) {
        let kind = self.message.kind();
        let flags = self.message.flags();
        packet.set_magic(MAGIC);
        packet.set_version(VERSION);
        packet.set_kind_raw(kind as u8);
        packet.set_flags(flags);
        // `buffer_len() <= MAX_PACKET_LEN <= u16::MAX` (const-asserted above).
        packet.set_length(self.buffer_len() as u16);
        packet.set_sequence(self.sequence);
        packet.set_ts_emit_ns(self.ts_emit_ns);
        match &self.message {
            Message::Pose(pose) => {
                packet.set_ts_capture_ns(pose.ts_capture_ns);
                packet.set_confidence(pose.confidence);
                for (i, joint) in pose.joints_in_head_m.iter().enumerate() {
                    packet.set_joint_in_head_m(i, *joint);
                }
                if let Some(rotations) = &pose.rotations {
                    for (i, q) in rotations.iter().enumerate() {
                        packet.set_rotation(i, *q);
                    }
                }
                if let Some(betas) = &pose.betas {
                    for (i, b) in betas.iter().enumerate() {
                        packet.set_beta(i, *b);
                    }
                }
                if let Some(mask) = pose.in_view_mask {
                    packet.set_in_view_mask(mask);
                }
            }
            Message::Heartbeat(hb) => {
                packet.set_frames_captured(hb.frames_captured);
                packet.set_frames_dropped(hb.frames_dropped);
                packet.set_uptime_ns(hb.uptime_ns);
            }
            Message::Status(st) => {
                packet.set_frames_captured(st.frames_captured);
                packet.set_dropped_stale(st.dropped_stale);
                packet.set_dropped_corrupt(st.dropped_corrupt);
                packet.set_camera_reopens(st.camera_reopens);
                packet.set_state_raw(st.state as u8);
                packet.set_reserved(0);
                packet.set_code(st.code);
            }
        }
        packet.fill_crc();
    }

    /// Emits into a buffer of the maximal size and returns the packet's bytes.
    pub fn write_to<'b>(&self, buf: &'b mut [u8; MAX_PACKET_LEN]) -> &'b [u8] {
        let len = self.buffer_len();
        let (head, _) = buf.split_at_mut(len.min(MAX_PACKET_LEN));
        self.emit(&mut Packet::new_unchecked(&mut *head));
        head
    }
}

/// A sender's packet counter (`PROTOCOL.md`, "Sequence"): one per sender, over all kinds,
/// advanced for every packet the sender tries to send, wrapping at `u32::MAX`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SequenceCounter {
    next: u32,
}

impl SequenceCounter {
    pub const fn starting_at(next: u32) -> Self {
        SequenceCounter { next }
    }

    /// The packet for `message` with the next number; the counter advances.
    pub fn stamp(&mut self, ts_emit_ns: u64, message: &Message) -> Repr {
        let sequence = self.next;
        self.next = self.next.wrapping_add(1);
        Repr {
            sequence,
            ts_emit_ns,
            message: *message,
        }
    }

    /// The number the next `stamp` will use.
    pub const fn peek(&self) -> u32 {
        self.next
    }
}

fn check_finite<'a>(
    field: &'static str,
    values: impl Iterator<Item = &'a f32>,
) -> Result<(), DecodeError> {
    match values.enumerate().find(|(_, v)| !v.is_finite()) {
        Some((index, _)) => Err(DecodeError::NonFinite { field, index }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn golden_joints() -> [[f32; 3]; NUM_JOINTS] {
        let mut joints = [[0.0; 3]; NUM_JOINTS];
        for (j, joint) in joints.iter_mut().enumerate() {
            let j = j as f32;
            *joint = [j / 16.0, -(j / 8.0) - 0.25, 0.5 + j / 32.0];
        }
        joints
    }

    fn golden_rotations() -> [[f32; 4]; NUM_JOINTS] {
        let mut rotations = [[0.0, 0.0, 0.0, 1.0]; NUM_JOINTS];
        for q in rotations.iter_mut().skip(1).step_by(2) {
            *q = [0.5; 4];
        }
        rotations
    }

    fn pose_repr(sequence: u32, rotations: bool, betas: bool) -> Repr {
        let mut b = [0.0; BETA_COUNT];
        for (i, beta) in b.iter_mut().enumerate() {
            *beta = -1.0 + 0.25 * i as f32;
        }
        Repr {
            sequence,
            ts_emit_ns: 1_012_500_000,
            message: Message::Pose(LinkPose {
                ts_capture_ns: 1_000_000_000,
                confidence: 0.75,
                joints_in_head_m: golden_joints(),
                rotations: rotations.then(golden_rotations),
                betas: betas.then_some(b),
                root_relative: false,
                in_view_mask: None,
            }),
        }
    }

    fn heartbeat_repr() -> Repr {
        Repr {
            sequence: 9,
            ts_emit_ns: 2_000_000_000,
            message: Message::Heartbeat(Heartbeat {
                frames_captured: 1830,
                frames_dropped: 12,
                uptime_ns: 61_000_000_000,
            }),
        }
    }

    fn status_repr() -> Repr {
        Repr {
            sequence: 10,
            ts_emit_ns: 3_000_000_000,
            message: Message::Status(Status {
                state: TrackingState::NoCamera,
                code: 19,
                frames_captured: 1830,
                dropped_stale: 40,
                dropped_corrupt: 2,
                camera_reopens: 3,
            }),
        }
    }

    /// (bytes, value) pairs; bytes from the Python peer script.
    fn goldens() -> [(&'static [u8], Repr); 3] {
        [
            (&HEARTBEAT_BYTES, heartbeat_repr()),
            (&STATUS_BYTES, status_repr()),
            (&POSE_BYTES, pose_repr(8, false, false)),
        ]
    }

    #[test]
    fn test_parse() -> Result<(), DecodeError> {
        for (bytes, expected) in goldens() {
            let packet = Packet::new_checked(bytes)?;
            assert_eq!(Repr::parse(&packet)?, expected);
        }
        let packet = Packet::new_checked(&HEARTBEAT_BYTES[..])?;
        assert_eq!(packet.kind(), Some(Kind::Heartbeat));
        assert_eq!(packet.sequence(), 9);
        assert_eq!(packet.length(), 40);
        assert_eq!(packet.stored_crc(), 0xf639_7398);
        let packet = Packet::new_checked(&POSE_BYTES[..])?;
        assert_eq!(
            packet.joint_in_head_m(23),
            Some([23.0 / 16.0, -(23.0 / 8.0) - 0.25, 0.5 + 23.0 / 32.0])
        );
        assert_eq!(packet.joint_in_head_m(24), None);
        assert_eq!(packet.rotation(0), None);
        assert_eq!(packet.beta(0), None);
        Ok(())
    }

    #[test]
    fn test_emit() {
        for (bytes, repr) in goldens() {
            let mut buf = [0xa5u8; MAX_PACKET_LEN];
            assert_eq!(repr.buffer_len(), bytes.len());
            assert_eq!(repr.write_to(&mut buf), bytes);
            // Bytes past the packet are left alone.
            assert!(buf[bytes.len()..].iter().all(|&b| b == 0xa5));
        }
    }

    #[test]
    fn test_round_trip_optional_fields() -> Result<(), DecodeError> {
        let mut buf = [0u8; MAX_PACKET_LEN];
        for (rotations, betas) in [(false, false), (true, false), (false, true), (true, true)] {
            let repr = pose_repr(u32::MAX, rotations, betas);
            let bytes = repr.write_to(&mut buf);
            assert_eq!(bytes.len(), packet_len(Kind::Pose, repr.message.flags()));
            assert_eq!(Repr::from_bytes(bytes)?, repr);
            let packet = Packet::new_checked(bytes)?;
            assert_eq!(packet.rotation(1), rotations.then_some([0.5; 4]));
            assert_eq!(packet.beta(9), betas.then_some(1.25));
        }
        assert_eq!(pose_repr(0, true, true).buffer_len(), MAX_PACKET_LEN - 4);
        // The in-view mask goes last, after rotations and betas.
        let mut repr = pose_repr(3, true, true);
        if let Message::Pose(p) = &mut repr.message {
            p.in_view_mask = Some(0x00a5_5a5a);
        }
        assert_eq!(repr.buffer_len(), MAX_PACKET_LEN);
        let bytes = repr.write_to(&mut buf);
        assert_eq!(&bytes[744..748], &0x00a5_5a5au32.to_le_bytes());
        assert_eq!(Repr::from_bytes(bytes)?, repr);
        assert_eq!(Packet::new_checked(bytes)?.in_view_mask(), Some(0x00a5_5a5a));
        // Bits past the 24 joints are refused, by senders and receivers.
        if let Message::Pose(p) = &mut repr.message {
            p.in_view_mask = Some(1 << 24);
        }
        assert!(matches!(repr.check_values(), Err(DecodeError::OutOfRange { field: "in_view_mask", .. })));
        let bytes = repr.write_to(&mut buf);
        assert!(matches!(Repr::from_bytes(bytes), Err(DecodeError::OutOfRange { field: "in_view_mask", .. })));
        Ok(())
    }

    #[test]
    fn test_root_relative_flag() -> Result<(), DecodeError> {
        let mut buf = [0u8; MAX_PACKET_LEN];
        let mut repr = pose_repr(7, true, false);
        if let Message::Pose(p) = &mut repr.message {
            p.root_relative = true;
        }
        assert_eq!(repr.message.flags(), FLAG_ROTATIONS | FLAG_ROOT_RELATIVE);
        let bytes = repr.write_to(&mut buf);
        // The flag does not change the length; it is bit 2 of the flags field.
        assert_eq!(bytes.len(), packet_len(Kind::Pose, FLAG_ROTATIONS));
        assert_eq!(&bytes[4..6], &[0x05, 0x00]);
        assert_eq!(Repr::from_bytes(bytes)?, repr);
        // With the in-view mask: 4 more bytes, as without the flag.
        if let Message::Pose(p) = &mut repr.message {
            p.in_view_mask = Some(0x00ff_0001);
        }
        let bytes = repr.write_to(&mut buf);
        assert_eq!(bytes.len(), packet_len(Kind::Pose, FLAG_ROTATIONS | FLAG_IN_VIEW));
        assert_eq!(bytes.len(), packet_len(Kind::Pose, FLAG_ROTATIONS | FLAG_ROOT_RELATIVE | FLAG_IN_VIEW));
        assert_eq!(&bytes[4..6], &[0x0d, 0x00]);
        assert_eq!(Repr::from_bytes(bytes)?, repr);
        Ok(())
    }

    #[test]
    fn test_impossible_len() {
        // Every truncation.
        for (bytes, _) in goldens() {
            for cut in 0..bytes.len() {
                let needed = if cut < 20 { 20 } else { bytes.len() };
                assert_eq!(
                    Repr::from_bytes(&bytes[..cut]),
                    Err(DecodeError::Truncated { needed, got: cut }),
                    "cut at {cut}"
                );
            }
        }
        // A trailing byte.
        let mut long = [0u8; 41];
        long[..40].copy_from_slice(&HEARTBEAT_BYTES);
        assert_eq!(
            Repr::from_bytes(&long),
            Err(DecodeError::Trailing {
                length: 40,
                got: 41
            })
        );
        // A length field that is not the kind's.
        let mut bytes = HEARTBEAT_BYTES;
        bytes[6] = 44;
        assert_eq!(
            Repr::from_bytes(&bytes),
            Err(DecodeError::BadLength {
                found: 44,
                expected: 40
            })
        );
        // An unknown kind whose length cannot be a packet.
        let mut bytes = HEARTBEAT_BYTES;
        bytes[3] = 9;
        bytes[6] = 3;
        assert_eq!(
            Repr::from_bytes(&bytes),
            Err(DecodeError::BadKind { found: 9 })
        );
    }

    #[test]
    fn every_bit_flip_is_rejected() {
        for (bytes, _) in goldens() {
            let mut copy = [0u8; MAX_PACKET_LEN];
            let copy = &mut copy[..bytes.len()];
            for bit in 0..bytes.len() * 8 {
                copy.copy_from_slice(bytes);
                copy[bit / 8] ^= 1 << (bit % 8);
                assert!(
                    Repr::from_bytes(copy).is_err(),
                    "bit {bit} of a {}-byte packet",
                    bytes.len()
                );
            }
        }
    }

    #[test]
    fn header_errors_name_the_field() {
        let mut bytes = STATUS_BYTES;
        bytes[0] = b'X';
        assert_eq!(
            Repr::from_bytes(&bytes),
            Err(DecodeError::BadMagic {
                found: [b'X', b'M']
            })
        );
        let mut bytes = STATUS_BYTES;
        bytes[2] = 1;
        assert_eq!(
            Repr::from_bytes(&bytes),
            Err(DecodeError::BadVersion {
                found: 1,
                expected: 2
            })
        );
        let mut bytes = STATUS_BYTES;
        bytes[4] = 1;
        assert_eq!(
            Repr::from_bytes(&bytes),
            Err(DecodeError::BadFlags {
                kind: Kind::Status,
                found: 1,
                allowed: 0
            })
        );
        let mut bytes = POSE_BYTES;
        bytes[5] = 0x80;
        assert_eq!(
            Repr::from_bytes(&bytes),
            Err(DecodeError::BadFlags {
                kind: Kind::Pose,
                found: 0x8000,
                allowed: FLAG_ROTATIONS | FLAG_BETAS | FLAG_ROOT_RELATIVE | FLAG_IN_VIEW
            })
        );
        let mut bytes = STATUS_BYTES;
        bytes[12] ^= 1;
        assert_eq!(
            Repr::from_bytes(&bytes),
            Err(DecodeError::Checksum {
                stored: 0xa6fe_88ae,
                computed: Packet::new_unchecked(&bytes[..]).computed_crc()
            })
        );
    }

    /// Re-seals `bytes` after an edit, so that the value checks behind the CRC are reached.
    fn reseal(bytes: &mut [u8]) -> Result<Repr, DecodeError> {
        let mut packet = Packet::new_unchecked(&mut *bytes);
        packet.fill_crc();
        Repr::from_bytes(bytes)
    }

    #[test]
    fn values_behind_a_valid_crc_are_checked() {
        let mut bytes = POSE_BYTES;
        bytes[32 + 12 * 5 + 4..32 + 12 * 5 + 8].copy_from_slice(&f32::NAN.to_le_bytes());
        assert_eq!(
            reseal(&mut bytes),
            Err(DecodeError::NonFinite {
                field: "joints_in_head_m",
                index: 16
            })
        );
        let mut bytes = POSE_BYTES;
        bytes[28..32].copy_from_slice(&1.5f32.to_le_bytes());
        assert_eq!(
            reseal(&mut bytes),
            Err(DecodeError::OutOfRange {
                field: "confidence",
                expected: "0..=1, or -1 (unknown)"
            })
        );
        // -1 is the one value outside 0..=1 that is allowed: "unknown".
        let mut bytes = POSE_BYTES;
        bytes[28..32].copy_from_slice(&CONFIDENCE_UNKNOWN.to_le_bytes());
        assert!(matches!(reseal(&mut bytes), Ok(Repr { message: Message::Pose(LinkPose { confidence, .. }), .. }) if confidence == -1.0));
        let mut bytes = POSE_BYTES;
        bytes[28..32].copy_from_slice(&f32::INFINITY.to_le_bytes());
        assert_eq!(
            reseal(&mut bytes),
            Err(DecodeError::NonFinite {
                field: "confidence",
                index: 0
            })
        );
        let mut bytes = STATUS_BYTES;
        bytes[36] = 3;
        assert!(matches!(
            reseal(&mut bytes),
            Err(DecodeError::OutOfRange { field: "state", .. })
        ));
        let mut bytes = STATUS_BYTES;
        bytes[37] = 1;
        assert_eq!(
            reseal(&mut bytes),
            Err(DecodeError::OutOfRange {
                field: "reserved",
                expected: "0"
            })
        );
        // An unknown kind with a valid CRC: well formed, from a newer sender.
        let mut bytes = HEARTBEAT_BYTES;
        bytes[3] = 200;
        assert_eq!(reseal(&mut bytes), Err(DecodeError::BadKind { found: 200 }));
    }

    #[test]
    fn accessors_do_not_panic_on_short_buffers() {
        let packet = Packet::new_unchecked(&HEARTBEAT_BYTES[..7]);
        assert_eq!(packet.sequence(), 0);
        assert_eq!(packet.joint_in_head_m(23), Some([0.0; 3]));
        let _ = packet.computed_crc();
        // Emitting into too short a buffer drops what does not fit.
        let mut short = [0u8; 5];
        pose_repr(1, true, true).emit(&mut Packet::new_unchecked(&mut short[..]));
        assert!(Repr::from_bytes(&short).is_err());
    }

    #[test]
    fn sender_value_checks() {
        let mut repr = pose_repr(1, true, true);
        if let Message::Pose(p) = &mut repr.message {
            if let Some(r) = &mut p.rotations {
                r[3][2] = f32::NEG_INFINITY;
            }
        }
        assert_eq!(
            repr.check_values(),
            Err(DecodeError::NonFinite {
                field: "rotations",
                index: 14
            })
        );
    }

    /// From `tests/peers/link/golden_packets.py` (Python struct + zlib.crc32).
    #[rustfmt::skip]
    const HEARTBEAT_BYTES: [u8; 40] = [
        0x46, 0x4d, 0x02, 0x02, 0x00, 0x00, 0x28, 0x00, 0x09, 0x00, 0x00, 0x00, 0x00, 0x94, 0x35, 0x77,
        0x00, 0x00, 0x00, 0x00, 0x26, 0x07, 0x00, 0x00, 0x0c, 0x00, 0x00, 0x00, 0x00, 0x22, 0xe2, 0x33,
        0x0e, 0x00, 0x00, 0x00, 0x98, 0x73, 0x39, 0xf6,
    ];

    /// From `tests/peers/link/golden_packets.py` (Python struct + zlib.crc32).
    #[rustfmt::skip]
    const STATUS_BYTES: [u8; 44] = [
        0x46, 0x4d, 0x02, 0x03, 0x00, 0x00, 0x2c, 0x00, 0x0a, 0x00, 0x00, 0x00, 0x00, 0x5e, 0xd0, 0xb2,
        0x00, 0x00, 0x00, 0x00, 0x26, 0x07, 0x00, 0x00, 0x28, 0x00, 0x00, 0x00, 0x02, 0x00, 0x00, 0x00,
        0x03, 0x00, 0x00, 0x00, 0x01, 0x00, 0x13, 0x00, 0xae, 0x88, 0xfe, 0xa6,
    ];

    /// From `tests/peers/link/golden_packets.py` (Python struct + zlib.crc32).
    #[rustfmt::skip]
    const POSE_BYTES: [u8; 324] = [
        0x46, 0x4d, 0x02, 0x01, 0x00, 0x00, 0x44, 0x01, 0x08, 0x00, 0x00, 0x00, 0x20, 0x86, 0x59, 0x3c,
        0x00, 0x00, 0x00, 0x00, 0x00, 0xca, 0x9a, 0x3b, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x40, 0x3f,
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x80, 0xbe, 0x00, 0x00, 0x00, 0x3f, 0x00, 0x00, 0x80, 0x3d,
        0x00, 0x00, 0xc0, 0xbe, 0x00, 0x00, 0x08, 0x3f, 0x00, 0x00, 0x00, 0x3e, 0x00, 0x00, 0x00, 0xbf,
        0x00, 0x00, 0x10, 0x3f, 0x00, 0x00, 0x40, 0x3e, 0x00, 0x00, 0x20, 0xbf, 0x00, 0x00, 0x18, 0x3f,
        0x00, 0x00, 0x80, 0x3e, 0x00, 0x00, 0x40, 0xbf, 0x00, 0x00, 0x20, 0x3f, 0x00, 0x00, 0xa0, 0x3e,
        0x00, 0x00, 0x60, 0xbf, 0x00, 0x00, 0x28, 0x3f, 0x00, 0x00, 0xc0, 0x3e, 0x00, 0x00, 0x80, 0xbf,
        0x00, 0x00, 0x30, 0x3f, 0x00, 0x00, 0xe0, 0x3e, 0x00, 0x00, 0x90, 0xbf, 0x00, 0x00, 0x38, 0x3f,
        0x00, 0x00, 0x00, 0x3f, 0x00, 0x00, 0xa0, 0xbf, 0x00, 0x00, 0x40, 0x3f, 0x00, 0x00, 0x10, 0x3f,
        0x00, 0x00, 0xb0, 0xbf, 0x00, 0x00, 0x48, 0x3f, 0x00, 0x00, 0x20, 0x3f, 0x00, 0x00, 0xc0, 0xbf,
        0x00, 0x00, 0x50, 0x3f, 0x00, 0x00, 0x30, 0x3f, 0x00, 0x00, 0xd0, 0xbf, 0x00, 0x00, 0x58, 0x3f,
        0x00, 0x00, 0x40, 0x3f, 0x00, 0x00, 0xe0, 0xbf, 0x00, 0x00, 0x60, 0x3f, 0x00, 0x00, 0x50, 0x3f,
        0x00, 0x00, 0xf0, 0xbf, 0x00, 0x00, 0x68, 0x3f, 0x00, 0x00, 0x60, 0x3f, 0x00, 0x00, 0x00, 0xc0,
        0x00, 0x00, 0x70, 0x3f, 0x00, 0x00, 0x70, 0x3f, 0x00, 0x00, 0x08, 0xc0, 0x00, 0x00, 0x78, 0x3f,
        0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x10, 0xc0, 0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x88, 0x3f,
        0x00, 0x00, 0x18, 0xc0, 0x00, 0x00, 0x84, 0x3f, 0x00, 0x00, 0x90, 0x3f, 0x00, 0x00, 0x20, 0xc0,
        0x00, 0x00, 0x88, 0x3f, 0x00, 0x00, 0x98, 0x3f, 0x00, 0x00, 0x28, 0xc0, 0x00, 0x00, 0x8c, 0x3f,
        0x00, 0x00, 0xa0, 0x3f, 0x00, 0x00, 0x30, 0xc0, 0x00, 0x00, 0x90, 0x3f, 0x00, 0x00, 0xa8, 0x3f,
        0x00, 0x00, 0x38, 0xc0, 0x00, 0x00, 0x94, 0x3f, 0x00, 0x00, 0xb0, 0x3f, 0x00, 0x00, 0x40, 0xc0,
        0x00, 0x00, 0x98, 0x3f, 0x00, 0x00, 0xb8, 0x3f, 0x00, 0x00, 0x48, 0xc0, 0x00, 0x00, 0x9c, 0x3f,
        0x7e, 0x1c, 0x63, 0x60,
    ];
}
