//! The joint decoder's flash form: a versioned, CRC-32 checked, little-endian blob.
//!
//! Layout (all integers and floats little-endian; offsets in bytes):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 4 | magic `F2MJ` |
//! | 4 | 2 | version (u16, [`BLOB_VERSION`]) |
//! | 6 | 1 | joint count (u8, 24) |
//! | 7 | 1 | beta count (u8, 10) |
//! | 8 | 4 | payload length in bytes (u32, 3192) |
//! | 12 | 24 | parents (u8 each, root 255) |
//! | 36 | 288 | rest joints, f32 `[joint][xyz]`, metres |
//! | 324 | 2880 | joint shape directions, f32 `[joint][xyz][beta]` (SMPL's `(J, 3, 10)`), metres |
//! | 3204 | 4 | CRC-32/ISO-HDLC of bytes `[0, 3204)` |
//!
//! [`JointDecoderBlob`] is a checked view over the bytes (smoltcp style: `new_checked`
//! validates length, magic, version, dimensions and checksum, after which no accessor
//! can fail for an in-range index). It reads the floats in place with
//! `f32::from_le_bytes`, so any alignment is fine, `include_bytes!` included. Bytes after
//! the checksum (flash padding) are ignored.

use glam::Vec3;

use super::decoder::{BuildError, JointDecoder};
use super::{NUM_BETAS, NUM_JOINTS};

/// The blob's magic bytes.
pub const BLOB_MAGIC: [u8; 4] = *b"F2MJ";
/// The blob format version this build reads and writes.
pub const BLOB_VERSION: u16 = 1;

use crate::checksum::CRC32;

mod field {
    use super::{NUM_BETAS, NUM_JOINTS};
    use core::ops::Range;

    pub const MAGIC: Range<usize> = 0..4;
    pub const VERSION: Range<usize> = 4..6;
    pub const JOINTS: usize = 6;
    pub const BETAS: usize = 7;
    pub const PAYLOAD_LEN: Range<usize> = 8..12;
    pub const HEADER_LEN: usize = 12;
    pub const PARENTS: usize = HEADER_LEN;
    pub const REST_JOINTS: usize = PARENTS + NUM_JOINTS;
    pub const SHAPE_DIRS: usize = REST_JOINTS + 4 * 3 * NUM_JOINTS;
    pub const PAYLOAD_LEN_VALUE: usize = SHAPE_DIRS + 4 * 3 * NUM_JOINTS * NUM_BETAS - HEADER_LEN;
    pub const CRC: usize = HEADER_LEN + PAYLOAD_LEN_VALUE;
    pub const TOTAL_LEN: usize = CRC + 4;
}

const _: () = assert!(field::PAYLOAD_LEN_VALUE == 3192);
const _: () = assert!(field::TOTAL_LEN == 3208);
// The f32 blocks are 4-aligned relative to the blob start (useful, not required).
const _: () = assert!(field::REST_JOINTS & 3 == 0 && field::SHAPE_DIRS & 3 == 0);

/// Why a blob was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum BlobError {
    /// Fewer bytes than the header or the header's payload length asks for.
    #[error("joint decoder blob truncated: needs {needed} bytes, got {got}")]
    Truncated {
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        got: usize,
    },
    /// The first four bytes are not [`BLOB_MAGIC`].
    #[error("joint decoder blob: bad magic {found:02x?} (expected {BLOB_MAGIC:02x?}, \"F2MJ\")")]
    BadMagic {
        /// The bytes found.
        found: [u8; 4],
    },
    /// A version this build cannot read.
    #[error("joint decoder blob: version {found} (expected {expected})")]
    BadVersion {
        /// The version found.
        found: u16,
        /// The version this build reads.
        expected: u16,
    },
    /// A header dimension differs from this build's (joint count, beta count, payload length).
    #[error("joint decoder blob: header field `{field}` is {found} (expected {expected})")]
    BadDims {
        /// `joint count`, `beta count` or `payload length`.
        field: &'static str,
        /// The value found.
        found: u32,
        /// The value expected.
        expected: u32,
    },
    /// The stored CRC-32 does not match the bytes.
    #[error("joint decoder blob: checksum {stored:#010x} stored, {computed:#010x} computed (corrupted flash?)")]
    Checksum {
        /// The CRC stored in the blob.
        stored: u32,
        /// The CRC of the header and payload.
        computed: u32,
    },
    /// The payload passed the checksum but is not a valid decoder.
    #[error("joint decoder blob payload: {0}")]
    Invalid(BuildError),
}

impl From<BuildError> for BlobError {
    fn from(e: BuildError) -> Self {
        Self::Invalid(e)
    }
}

/// Why [`JointDecoder::to_blob`] could not write.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EncodeBlobError {
    /// The output buffer is too small.
    #[error("joint decoder blob needs a {needed}-byte buffer, got {got}")]
    BufferTooSmall {
        /// [`JointDecoder::BLOB_LEN`].
        needed: usize,
        /// The buffer's length.
        got: usize,
    },
}

/// A checked view of a joint decoder blob (see the module docs for the layout).
#[derive(Debug, Clone, Copy)]
pub struct JointDecoderBlob<'a> {
    bytes: &'a [u8],
}

fn read_u32(bytes: &[u8], at: usize) -> Option<u32> {
    let b = bytes.get(at..at + 4)?;
    Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

fn read_f32(bytes: &[u8], at: usize) -> Option<f32> {
    read_u32(bytes, at).map(f32::from_bits)
}

impl<'a> JointDecoderBlob<'a> {
    /// Validates `bytes` (in this order: header length, magic, version, joint count, beta
    /// count, payload length, total length, CRC). Never panics.
    pub fn new_checked(bytes: &'a [u8]) -> Result<Self, BlobError> {
        let got = bytes.len();
        let header = bytes.get(..field::HEADER_LEN).ok_or(BlobError::Truncated { needed: field::HEADER_LEN, got })?;
        let mut magic = [0u8; 4];
        magic.copy_from_slice(&header[field::MAGIC]);
        if magic != BLOB_MAGIC {
            return Err(BlobError::BadMagic { found: magic });
        }
        let version = u16::from_le_bytes([header[field::VERSION.start], header[field::VERSION.start + 1]]);
        if version != BLOB_VERSION {
            return Err(BlobError::BadVersion { found: version, expected: BLOB_VERSION });
        }
        let dims = [
            ("joint count", header[field::JOINTS] as u32, NUM_JOINTS as u32),
            ("beta count", header[field::BETAS] as u32, NUM_BETAS as u32),
            ("payload length", read_u32(header, field::PAYLOAD_LEN.start).unwrap_or(0), field::PAYLOAD_LEN_VALUE as u32),
        ];
        for (name, found, expected) in dims {
            if found != expected {
                return Err(BlobError::BadDims { field: name, found, expected });
            }
        }
        let body = bytes.get(..field::CRC).ok_or(BlobError::Truncated { needed: field::TOTAL_LEN, got })?;
        let stored = read_u32(bytes, field::CRC).ok_or(BlobError::Truncated { needed: field::TOTAL_LEN, got })?;
        let computed = CRC32.checksum(body);
        if stored != computed {
            return Err(BlobError::Checksum { stored, computed });
        }
        Ok(Self { bytes })
    }

    /// The blob's length without trailing padding.
    pub fn len(&self) -> usize {
        field::TOTAL_LEN
    }

    /// Always false: a valid blob has a fixed, non-zero length.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Joint `joint`'s parent (255 for the root); `None` if `joint >= 24`.
    pub fn parent(&self, joint: usize) -> Option<u8> {
        if joint >= NUM_JOINTS {
            return None;
        }
        self.bytes.get(field::PARENTS + joint).copied()
    }

    /// Joint `joint`'s template position, metres; `None` if `joint >= 24`.
    pub fn rest_joint_m(&self, joint: usize) -> Option<Vec3> {
        if joint >= NUM_JOINTS {
            return None;
        }
        let at = field::REST_JOINTS + 12 * joint;
        Some(Vec3::new(read_f32(self.bytes, at)?, read_f32(self.bytes, at + 4)?, read_f32(self.bytes, at + 8)?))
    }

    /// Joint `joint`'s shape direction for beta `beta`, metres; `None` out of range.
    pub fn joint_shape_dir_m(&self, joint: usize, beta: usize) -> Option<Vec3> {
        if joint >= NUM_JOINTS || beta >= NUM_BETAS {
            return None;
        }
        let at = |axis: usize| field::SHAPE_DIRS + 4 * ((joint * 3 + axis) * NUM_BETAS + beta);
        Some(Vec3::new(
            read_f32(self.bytes, at(0))?,
            read_f32(self.bytes, at(1))?,
            read_f32(self.bytes, at(2))?,
        ))
    }

    /// Copies the values into a [`JointDecoder`] (3.2 KB), validating them.
    pub fn to_decoder(&self) -> Result<JointDecoder, BlobError> {
        let truncated = BlobError::Truncated { needed: field::TOTAL_LEN, got: self.bytes.len() };
        let mut rest = [Vec3::ZERO; NUM_JOINTS];
        let mut dirs = [[Vec3::ZERO; NUM_BETAS]; NUM_JOINTS];
        let mut parents = [0u8; NUM_JOINTS];
        for (j, ((parent, rest), dirs)) in parents.iter_mut().zip(rest.iter_mut()).zip(dirs.iter_mut()).enumerate() {
            *parent = self.parent(j).ok_or(truncated)?;
            *rest = self.rest_joint_m(j).ok_or(truncated)?;
            for (k, dir) in dirs.iter_mut().enumerate() {
                *dir = self.joint_shape_dir_m(j, k).ok_or(truncated)?;
            }
        }
        Ok(JointDecoder::new(rest, dirs, parents)?)
    }
}

impl JointDecoder {
    /// The length of [`Self::to_blob`]'s output, bytes.
    pub const BLOB_LEN: usize = field::TOTAL_LEN;

    /// Writes the flash blob into `out[..BLOB_LEN]` and returns [`Self::BLOB_LEN`].
    pub fn to_blob(&self, out: &mut [u8]) -> Result<usize, EncodeBlobError> {
        let got = out.len();
        let out = out
            .get_mut(..field::TOTAL_LEN)
            .ok_or(EncodeBlobError::BufferTooSmall { needed: field::TOTAL_LEN, got })?;
        out[field::MAGIC].copy_from_slice(&BLOB_MAGIC);
        out[field::VERSION].copy_from_slice(&BLOB_VERSION.to_le_bytes());
        out[field::JOINTS] = NUM_JOINTS as u8;
        out[field::BETAS] = NUM_BETAS as u8;
        out[field::PAYLOAD_LEN].copy_from_slice(&(field::PAYLOAD_LEN_VALUE as u32).to_le_bytes());
        out[field::PARENTS..field::REST_JOINTS].copy_from_slice(&self.parents);
        let rest_floats = self.rest_joints_m.iter().flat_map(|j| j.to_array());
        for (chunk, v) in out[field::REST_JOINTS..field::SHAPE_DIRS].chunks_exact_mut(4).zip(rest_floats) {
            chunk.copy_from_slice(&v.to_le_bytes());
        }
        let dir_floats = self
            .joint_shape_dirs_m
            .iter()
            .flat_map(|dirs| (0..3).flat_map(move |axis| dirs.iter().map(move |d| d[axis])));
        for (chunk, v) in out[field::SHAPE_DIRS..field::CRC].chunks_exact_mut(4).zip(dir_floats) {
            chunk.copy_from_slice(&v.to_le_bytes());
        }
        let crc = CRC32.checksum(&out[..field::CRC]);
        out[field::CRC..].copy_from_slice(&crc.to_le_bytes());
        Ok(field::TOTAL_LEN)
    }

    /// Reads a decoder from a blob (see [`JointDecoderBlob`]); `bytes` may be unaligned
    /// and may carry trailing padding.
    pub fn from_blob(bytes: &[u8]) -> Result<Self, BlobError> {
        JointDecoderBlob::new_checked(bytes)?.to_decoder()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::smpl::decoder::tests::test_decoder;

    fn blob() -> [u8; JointDecoder::BLOB_LEN] {
        let mut b = [0u8; JointDecoder::BLOB_LEN];
        assert_eq!(test_decoder().to_blob(&mut b), Ok(JointDecoder::BLOB_LEN));
        b
    }

    #[test]
    fn round_trip_is_exact_and_alignment_free() {
        let dec = test_decoder();
        let b = blob();
        assert_eq!(&b[..4], b"F2MJ");
        assert_eq!(JointDecoder::from_blob(&b).unwrap(), dec);
        // Unaligned start and trailing padding.
        let mut shifted = [0xffu8; JointDecoder::BLOB_LEN + 9];
        shifted[1..1 + JointDecoder::BLOB_LEN].copy_from_slice(&b);
        assert_eq!(JointDecoder::from_blob(&shifted[1..]).unwrap(), dec);
        let view = JointDecoderBlob::new_checked(&b).unwrap();
        assert_eq!(view.rest_joint_m(23), Some(dec.rest_joints_m()[23]));
        assert_eq!(view.joint_shape_dir_m(4, 9), Some(dec.joint_shape_dirs_m()[4][9]));
        assert_eq!(view.parent(0), Some(255));
        assert_eq!(view.parent(24), None);
        assert_eq!(view.joint_shape_dir_m(0, 10), None);
        // The shape block is [joint][xyz][beta].
        let at = field::SHAPE_DIRS + 4 * ((2 * 3 + 1) * NUM_BETAS + 5);
        let y = f32::from_le_bytes(b[at..at + 4].try_into().unwrap());
        assert_eq!(y, dec.joint_shape_dirs_m()[2][5].y);
    }

    #[test]
    fn every_truncation_is_an_error() {
        let b = blob();
        for len in 0..b.len() {
            match JointDecoder::from_blob(&b[..len]) {
                Err(BlobError::Truncated { needed, got }) => {
                    assert_eq!(got, len);
                    assert_eq!(needed, if len < 12 { 12 } else { JointDecoder::BLOB_LEN });
                }
                other => panic!("length {len}: {other:?}"),
            }
        }
    }

    #[test]
    fn every_flipped_byte_is_an_error() {
        let b = blob();
        for at in 0..b.len() {
            for mask in [0x01u8, 0x80, 0xff] {
                let mut c = b;
                c[at] ^= mask;
                let err = JointDecoder::from_blob(&c).unwrap_err();
                let expected_kind = match at {
                    0..=3 => matches!(err, BlobError::BadMagic { .. }),
                    4..=5 => matches!(err, BlobError::BadVersion { .. }),
                    6..=11 => matches!(err, BlobError::BadDims { .. }),
                    _ => matches!(err, BlobError::Checksum { .. }),
                };
                assert!(expected_kind, "byte {at} ^ {mask:#x}: {err:?}");
            }
        }
    }

    #[test]
    fn checksummed_but_invalid_payload_is_rejected() {
        let mut b = blob();
        b[field::PARENTS + 3] = 7; // parent of joint 3 must be < 3
        let crc = CRC32.checksum(&b[..field::CRC]);
        b[field::CRC..].copy_from_slice(&crc.to_le_bytes());
        assert_eq!(
            JointDecoder::from_blob(&b),
            Err(BlobError::Invalid(BuildError::BadParent { joint: 3, parent: 7 }))
        );
        let mut b = blob();
        b[field::REST_JOINTS..field::REST_JOINTS + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        let crc = CRC32.checksum(&b[..field::CRC]);
        b[field::CRC..].copy_from_slice(&crc.to_le_bytes());
        assert!(matches!(JointDecoder::from_blob(&b), Err(BlobError::Invalid(BuildError::NonFinite { .. }))));
    }

    #[test]
    fn small_output_buffer_is_an_error() {
        let mut small = [0u8; 100];
        assert_eq!(
            test_decoder().to_blob(&mut small),
            Err(EncodeBlobError::BufferTooSmall { needed: JointDecoder::BLOB_LEN, got: 100 })
        );
    }
}
