//! The table container: one versioned, checksummed file format for every table the
//! translate-time tools make and the device maps or `include_bytes!`s (remap, EPE index,
//! EPE, and later kinds such as the joint decoder).
//!
//! Contract (byte layout in `docs/tables.md`; all integers little-endian):
//! - A 128-byte header, then the payload at offset 128 (a multiple of 64), then nothing.
//! - The header names the kind, the element type ([`DType`]), up to 4 dims (the payload is
//!   exactly `product(dims) * dtype.size()` bytes), kind-specific parameters, and the
//!   calibration fingerprint and model id the table was made for.
//! - CRC-32 (ISO-HDLC, as zlib) over header bytes `[0, 124)` followed by the payload is
//!   stored at `[124, 128)`.
//! - [`Table::parse`] checks everything before returning, so a truncated or corrupted
//!   table is an error, never a panic; typed views ([`Table::as_f32`], ...) borrow the
//!   payload zero-copy after checking dtype and alignment. Payload alignment is the
//!   caller's: use [`include_table!`] for `include_bytes!` data, or [`TableFile`] (mmap).
//! - Zero-copy views need a little-endian target (aarch64, x86); on others they are an
//!   error.
//!
//! Parsing and encoding into a caller buffer are `no_std`; [`TableFile`] (`file.rs`, the
//! mmap) and [`encode_vec`] need `std`; `include.rs` holds [`include_table!`]. FNV-1a, the
//! hash of fingerprints and model ids, is `crate::hash` (re-exported here).

pub use crate::hash::Fnv1a64;

#[cfg(feature = "std")]
mod file;
mod include;

#[cfg(feature = "std")]
pub use file::{TableFile, TableFileError};
pub use include::Aligned64;

/// File magic, bytes `[0, 8)`.
pub const MAGIC: [u8; 8] = *b"F2MTABLE";
/// Container version this code reads and writes.
pub const VERSION: u16 = 1;
/// Header size; also the payload offset.
pub const HEADER_LEN: usize = 128;
/// Payload alignment guaranteed by the layout (relative to the start of the table).
pub const PAYLOAD_ALIGN: usize = 64;
/// Number of kind-specific `u32` parameters in the header.
pub const N_HEADER_PARAMS: usize = 8;

const _: () = assert!(HEADER_LEN % PAYLOAD_ALIGN == 0);

/// Byte offsets of the header fields.
mod field {
    use core::ops::Range;
    pub const MAGIC: Range<usize> = 0..8;
    pub const VERSION: Range<usize> = 8..10;
    pub const KIND: Range<usize> = 10..12;
    pub const DTYPE: Range<usize> = 12..14;
    pub const NDIM: Range<usize> = 14..16;
    pub const DIMS: Range<usize> = 16..32;
    pub const CALIBRATION: Range<usize> = 32..40;
    pub const MODEL: Range<usize> = 40..48;
    pub const SCALE: Range<usize> = 48..52;
    pub const PAYLOAD_OFFSET: Range<usize> = 52..56;
    pub const PAYLOAD_LEN: Range<usize> = 56..64;
    pub const PARAMS: Range<usize> = 64..96;
    // 96..124 reserved, written as zeros.
    pub const CRC: Range<usize> = 124..128;
}

/// CRC-32/ISO-HDLC (zlib's `crc32`).
use crate::checksum::CRC32;

/// What a table holds. A `u16` newtype so that readers accept kinds they do not know.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TableKind(pub u16);

impl TableKind {
    /// Fisheye -> equirect lookup, dtype `RemapEntry`, dims `[out_h, out_w]`,
    /// params `[src_w, src_h, fov_h_mdeg, fov_v_mdeg, 0, ...]`.
    pub const REMAP: TableKind = TableKind(1);
    /// EPE index per token, dtype `u16`, dims `[T]`, params `[bins, patch, tw, th,
    /// fov_h_mdeg, fov_v_mdeg, 0, 0]`.
    pub const EPE_INDEX: TableKind = TableKind(2);
    /// The EPE tensor, dtype `f32`, dims `[T, C]`, params as `EPE_INDEX`.
    pub const EPE: TableKind = TableKind(3);
    /// Reserved for the compact joint decoder blob.
    pub const JOINT_DECODER: TableKind = TableKind(4);

    pub fn name(self) -> &'static str {
        match self {
            Self::REMAP => "remap",
            Self::EPE_INDEX => "epe_index",
            Self::EPE => "epe",
            Self::JOINT_DECODER => "joint_decoder",
            _ => "unknown",
        }
    }
}

impl core::fmt::Display for TableKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{} ({})", self.name(), self.0)
    }
}

/// Element type of the payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum DType {
    F32 = 1,
    F16 = 2,
    /// `value = q * scale` (the header's `scale`).
    I8 = 3,
    U16 = 4,
    U32 = 5,
    /// `remap::RemapEntry`, 12 bytes (`repr(C)`, six `u16`).
    RemapEntry = 6,
    U8 = 7,
}

impl DType {
    pub fn from_u16(v: u16) -> Option<DType> {
        Some(match v {
            1 => DType::F32,
            2 => DType::F16,
            3 => DType::I8,
            4 => DType::U16,
            5 => DType::U32,
            6 => DType::RemapEntry,
            7 => DType::U8,
            _ => return None,
        })
    }

    /// Bytes per element.
    pub const fn size(self) -> usize {
        match self {
            DType::F32 | DType::U32 => 4,
            DType::F16 | DType::U16 => 2,
            DType::I8 | DType::U8 => 1,
            DType::RemapEntry => 12,
        }
    }

    /// Alignment a zero-copy view of this dtype needs.
    pub const fn align(self) -> usize {
        match self {
            DType::F32 | DType::U32 => 4,
            DType::F16 | DType::U16 | DType::RemapEntry => 2,
            DType::I8 | DType::U8 => 1,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            DType::F32 => "f32",
            DType::F16 => "f16",
            DType::I8 => "i8",
            DType::U16 => "u16",
            DType::U32 => "u32",
            DType::RemapEntry => "remap_entry",
            DType::U8 => "u8",
        }
    }
}

impl core::fmt::Display for DType {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// Up to four dims; unused trailing dims are 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Dims {
    pub ndim: u8,
    pub dims: [u32; 4],
}

impl Dims {
    /// `None` for more than 4 dims.
    pub fn new(d: &[u32]) -> Option<Dims> {
        if d.is_empty() || d.len() > 4 {
            return None;
        }
        let mut dims = [0; 4];
        dims[..d.len()].copy_from_slice(d);
        Some(Dims {
            ndim: d.len() as u8,
            dims,
        })
    }

    pub fn as_slice(&self) -> &[u32] {
        &self.dims[..usize::from(self.ndim).min(4)]
    }

    /// Number of elements (`None` on overflow).
    pub fn count(&self) -> Option<u64> {
        self.as_slice()
            .iter()
            .try_fold(1u64, |a, &d| a.checked_mul(u64::from(d)))
    }
}

impl core::fmt::Display for Dims {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("[")?;
        for (i, d) in self.as_slice().iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{d}")?;
        }
        f.write_str("]")
    }
}

/// The parsed header.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableHeader {
    pub kind: TableKind,
    pub dtype: DType,
    pub dims: Dims,
    /// Dequantisation scale for `I8`; 1.0 otherwise.
    pub scale: f32,
    /// [`crate::lens::Calibration::fingerprint`] of the calibration the table was made
    /// for; 0 for tables that do not depend on the lens (EPE).
    pub calibration: u64,
    /// `model::meta::ModelMeta::input_id` of the model it was made for (0: none): the
    /// model's input contract, shared by its f32 and int8 forms.
    pub model: u64,
    /// Kind-specific parameters (see [`TableKind`]).
    pub params: [u32; N_HEADER_PARAMS],
}

impl TableHeader {
    /// Payload bytes this header describes (`None` on overflow).
    pub fn payload_len(&self) -> Option<u64> {
        self.dims.count()?.checked_mul(self.dtype.size() as u64)
    }
}

/// Why a table cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum TableError {
    #[error("table truncated: expected at least {needed} bytes, found {found}")]
    Truncated { needed: u64, found: usize },
    #[error("table magic: expected \"F2MTABLE\", found {found:02x?}")]
    BadMagic { found: [u8; 8] },
    #[error("table version: expected {expected}, found {found}")]
    BadVersion { expected: u16, found: u16 },
    #[error("table checksum: expected crc32 {expected:#010x}, computed {found:#010x}")]
    Checksum { expected: u32, found: u32 },
    #[error("table kind: expected {expected}, found {found}")]
    WrongKind {
        expected: TableKind,
        found: TableKind,
    },
    #[error("table dtype: expected {expected}, found {found}")]
    DtypeMismatch {
        expected: &'static str,
        found: &'static str,
    },
    #[error("table dtype: unknown code {found}")]
    UnknownDtype { found: u16 },
    #[error("table dims: {what}")]
    BadDims { what: &'static str },
    #[error("table dims: expected {expected}, found {found}")]
    DimsMismatch { expected: Dims, found: Dims },
    #[error(
        "table payload_len: the dims and dtype need {expected} bytes, the header says {found}"
    )]
    PayloadLen { expected: u64, found: u64 },
    #[error("table payload_offset: expected {expected}, found {found}")]
    PayloadOffset { expected: u32, found: u32 },
    #[error("table length: expected exactly {expected} bytes, found {found}")]
    TrailingBytes { expected: u64, found: usize },
    #[error("table scale: expected a finite number > 0 for i8 and 1.0 otherwise, found {found}")]
    BadScale { found: f32 },
    #[error("table payload: expected an address aligned to {align} bytes for {dtype}")]
    Misaligned { dtype: &'static str, align: usize },
    #[error("table payload: zero-copy views need a little-endian target")]
    BigEndian,
    #[error("table {field}: made for {found:#018x}, expected {expected:#018x}")]
    Mismatch {
        field: &'static str,
        expected: u64,
        found: u64,
    },
    #[error("table output buffer: expected at least {expected} bytes, found {found}")]
    OutputLen { expected: usize, found: usize },
    #[error("table param {index}: expected {expected}, found {found}")]
    Param {
        index: usize,
        expected: u32,
        found: u32,
    },
}

fn u16_at(b: &[u8], r: core::ops::Range<usize>) -> u16 {
    let mut a = [0u8; 2];
    if let Some(s) = b.get(r) {
        a.copy_from_slice(s);
    }
    u16::from_le_bytes(a)
}

fn u32_at(b: &[u8], r: core::ops::Range<usize>) -> u32 {
    let mut a = [0u8; 4];
    if let Some(s) = b.get(r) {
        a.copy_from_slice(s);
    }
    u32::from_le_bytes(a)
}

fn u64_at(b: &[u8], r: core::ops::Range<usize>) -> u64 {
    let mut a = [0u8; 8];
    if let Some(s) = b.get(r) {
        a.copy_from_slice(s);
    }
    u64::from_le_bytes(a)
}

/// A checked view over a whole table's bytes.
#[derive(Debug, Clone, Copy)]
pub struct Table<'a> {
    header: TableHeader,
    payload: &'a [u8],
}

impl<'a> Table<'a> {
    /// Check and parse a table (header, lengths, CRC).
    pub fn parse(bytes: &'a [u8]) -> Result<Table<'a>, TableError> {
        if bytes.len() < HEADER_LEN {
            return Err(TableError::Truncated {
                needed: HEADER_LEN as u64,
                found: bytes.len(),
            });
        }
        let mut magic = [0u8; 8];
        magic.copy_from_slice(&bytes[field::MAGIC]);
        if magic != MAGIC {
            return Err(TableError::BadMagic { found: magic });
        }
        let version = u16_at(bytes, field::VERSION);
        if version != VERSION {
            return Err(TableError::BadVersion {
                expected: VERSION,
                found: version,
            });
        }
        let offset = u32_at(bytes, field::PAYLOAD_OFFSET);
        if offset as usize != HEADER_LEN {
            return Err(TableError::PayloadOffset {
                expected: HEADER_LEN as u32,
                found: offset,
            });
        }
        let payload_len = u64_at(bytes, field::PAYLOAD_LEN);
        let total = payload_len
            .checked_add(HEADER_LEN as u64)
            .ok_or(TableError::Truncated {
                needed: u64::MAX,
                found: bytes.len(),
            })?;
        if (bytes.len() as u64) < total {
            return Err(TableError::Truncated {
                needed: total,
                found: bytes.len(),
            });
        }
        if (bytes.len() as u64) > total {
            return Err(TableError::TrailingBytes {
                expected: total,
                found: bytes.len(),
            });
        }
        let payload = &bytes[HEADER_LEN..];
        let stored = u32_at(bytes, field::CRC);
        let mut digest = CRC32.digest();
        digest.update(&bytes[..field::CRC.start]);
        digest.update(payload);
        let computed = digest.finalize();
        if stored != computed {
            return Err(TableError::Checksum {
                expected: stored,
                found: computed,
            });
        }
        let dtype_code = u16_at(bytes, field::DTYPE);
        let dtype =
            DType::from_u16(dtype_code).ok_or(TableError::UnknownDtype { found: dtype_code })?;
        let ndim = u16_at(bytes, field::NDIM);
        if !(1..=4).contains(&ndim) {
            return Err(TableError::BadDims {
                what: "ndim must be 1 to 4",
            });
        }
        let mut dims = [0u32; 4];
        for (i, d) in dims.iter_mut().enumerate() {
            *d = u32_at(
                bytes,
                field::DIMS.start + 4 * i..field::DIMS.start + 4 * i + 4,
            );
        }
        if dims[usize::from(ndim)..].iter().any(|&d| d != 0) {
            return Err(TableError::BadDims {
                what: "dims past ndim must be 0",
            });
        }
        let dims = Dims {
            ndim: ndim as u8,
            dims,
        };
        let scale = f32::from_bits(u32_at(bytes, field::SCALE));
        let scale_ok = match dtype {
            DType::I8 => scale.is_finite() && scale > 0.0,
            _ => scale == 1.0,
        };
        if !scale_ok {
            return Err(TableError::BadScale { found: scale });
        }
        let mut params = [0u32; N_HEADER_PARAMS];
        for (i, p) in params.iter_mut().enumerate() {
            *p = u32_at(
                bytes,
                field::PARAMS.start + 4 * i..field::PARAMS.start + 4 * i + 4,
            );
        }
        let header = TableHeader {
            kind: TableKind(u16_at(bytes, field::KIND)),
            dtype,
            dims,
            scale,
            calibration: u64_at(bytes, field::CALIBRATION),
            model: u64_at(bytes, field::MODEL),
            params,
        };
        let expected = header.payload_len().ok_or(TableError::BadDims {
            what: "element count overflows",
        })?;
        if expected != payload_len {
            return Err(TableError::PayloadLen {
                expected,
                found: payload_len,
            });
        }
        Ok(Table { header, payload })
    }

    pub fn header(&self) -> &TableHeader {
        &self.header
    }

    pub fn kind(&self) -> TableKind {
        self.header.kind
    }

    pub fn dims(&self) -> &[u32] {
        self.header.dims.as_slice()
    }

    /// The raw payload bytes (little-endian elements).
    pub fn payload(&self) -> &'a [u8] {
        self.payload
    }

    pub fn expect_kind(&self, kind: TableKind) -> Result<(), TableError> {
        if self.header.kind == kind {
            Ok(())
        } else {
            Err(TableError::WrongKind {
                expected: kind,
                found: self.header.kind,
            })
        }
    }

    /// Checks dims; `None` entries match any size.
    pub fn expect_dims(&self, dims: &[Option<u32>]) -> Result<(), TableError> {
        let found = self.header.dims;
        let ok = dims.len() == usize::from(found.ndim)
            && dims
                .iter()
                .zip(found.as_slice())
                .all(|(want, &got)| want.is_none_or(|w| w == got));
        if ok {
            Ok(())
        } else {
            let mut e = [0u32; 4];
            for (slot, d) in e.iter_mut().zip(dims) {
                *slot = d.unwrap_or(0);
            }
            let expected = Dims {
                ndim: dims.len().min(4) as u8,
                dims: e,
            };
            Err(TableError::DimsMismatch { expected, found })
        }
    }

    /// Checks that the table was made for the calibration with this fingerprint.
    pub fn expect_calibration(&self, fingerprint: u64) -> Result<(), TableError> {
        if self.header.calibration == fingerprint {
            Ok(())
        } else {
            Err(TableError::Mismatch {
                field: "calibration",
                expected: fingerprint,
                found: self.header.calibration,
            })
        }
    }

    /// Checks that the table was made for the model with this id.
    pub fn expect_model(&self, model_id: u64) -> Result<(), TableError> {
        if self.header.model == model_id {
            Ok(())
        } else {
            Err(TableError::Mismatch {
                field: "model",
                expected: model_id,
                found: self.header.model,
            })
        }
    }

    fn view_check(&self, dtype: DType) -> Result<(), TableError> {
        if self.header.dtype != dtype {
            return Err(TableError::DtypeMismatch {
                expected: dtype.name(),
                found: self.header.dtype.name(),
            });
        }
        if cfg!(target_endian = "big") && dtype.size() > 1 {
            return Err(TableError::BigEndian);
        }
        if (self.payload.as_ptr() as usize) % dtype.align() != 0 {
            return Err(TableError::Misaligned {
                dtype: dtype.name(),
                align: dtype.align(),
            });
        }
        Ok(())
    }

    pub fn as_f32(&self) -> Result<&'a [f32], TableError> {
        self.view()
    }

    pub fn as_f16(&self) -> Result<&'a [half::f16], TableError> {
        self.view()
    }

    /// The quantised values and their scale (`value = q * scale`).
    pub fn as_i8(&self) -> Result<(&'a [i8], f32), TableError> {
        self.view_check(DType::I8)?;
        // SAFETY: i8 and u8 have the same layout and every bit pattern is valid.
        Ok((unsafe { cast_slice(self.payload) }, self.header.scale))
    }

    pub fn as_u8(&self) -> Result<&'a [u8], TableError> {
        self.view_check(DType::U8)?;
        Ok(self.payload)
    }

    pub fn as_u16(&self) -> Result<&'a [u16], TableError> {
        self.view()
    }

    pub fn as_u32(&self) -> Result<&'a [u32], TableError> {
        self.view()
    }

    /// The payload as a slice of `T`, zero-copy, after checking dtype and alignment: the
    /// view for element types that other modules define (`remap::RemapEntry`), so that
    /// the container names none of them.
    pub fn view<T: Element>(&self) -> Result<&'a [T], TableError> {
        self.view_check(T::DTYPE)?;
        // SAFETY: `Element`'s contract: `T` is plain old data of `T::DTYPE`'s size and
        // alignment; the dtype and the pointer's alignment were just checked, the length
        // (payload_len = count * size) at parse, and the target is little-endian like the
        // payload.
        Ok(unsafe { cast_slice(self.payload) })
    }
}

/// Reinterpret little-endian bytes as a slice of plain-old-data `T`.
///
/// # Safety
/// `T` must have no padding and accept every bit pattern; `bytes` must be aligned for `T`
/// (trailing bytes past a whole element are dropped).
unsafe fn cast_slice<T>(bytes: &[u8]) -> &[T] {
    let n = bytes.len() / core::mem::size_of::<T>();
    // SAFETY: the caller guarantees alignment and validity; `n` elements fit in `bytes`.
    unsafe { core::slice::from_raw_parts(bytes.as_ptr().cast::<T>(), n) }
}

/// An element type a table payload can be viewed as ([`Table::view`]).
///
/// # Safety
/// `T` must be plain old data: no padding, every bit pattern valid, little-endian fields,
/// `size_of::<T>() == DTYPE.size()` and `align_of::<T>() <= DTYPE.align()` (so at most
/// [`PAYLOAD_ALIGN`]).
pub unsafe trait Element: Copy {
    const DTYPE: DType;
}

// SAFETY: primitive little-endian numbers (`half::f16` is a `repr(transparent)` u16) of
// their dtype's size; every bit pattern is valid.
unsafe impl Element for f32 {
    const DTYPE: DType = DType::F32;
}
unsafe impl Element for half::f16 {
    const DTYPE: DType = DType::F16;
}
unsafe impl Element for u16 {
    const DTYPE: DType = DType::U16;
}
unsafe impl Element for u32 {
    const DTYPE: DType = DType::U32;
}

/// Bytes a table with `payload_len` payload bytes takes.
pub const fn encoded_len(payload_len: usize) -> usize {
    HEADER_LEN + payload_len
}

/// Write a table into `out` (at least [`encoded_len`] bytes); returns the length written.
/// `payload` must be the little-endian bytes of the header's dims and dtype.
pub fn encode_into(
    header: &TableHeader,
    payload: &[u8],
    out: &mut [u8],
) -> Result<usize, TableError> {
    let expected = header.payload_len().ok_or(TableError::BadDims {
        what: "element count overflows",
    })?;
    if expected != payload.len() as u64 {
        return Err(TableError::PayloadLen {
            expected,
            found: payload.len() as u64,
        });
    }
    let scale_ok = match header.dtype {
        DType::I8 => header.scale.is_finite() && header.scale > 0.0,
        _ => header.scale == 1.0,
    };
    if !scale_ok {
        return Err(TableError::BadScale {
            found: header.scale,
        });
    }
    if !(1..=4).contains(&header.dims.ndim)
        || header.dims.dims[usize::from(header.dims.ndim)..]
            .iter()
            .any(|&d| d != 0)
    {
        return Err(TableError::BadDims {
            what: "ndim must be 1 to 4 and dims past ndim 0",
        });
    }
    let total = encoded_len(payload.len());
    let Some(out) = out.get_mut(..total) else {
        return Err(TableError::OutputLen {
            expected: total,
            found: out.len(),
        });
    };
    let (h, p) = out.split_at_mut(HEADER_LEN);
    h.fill(0);
    h[field::MAGIC].copy_from_slice(&MAGIC);
    h[field::VERSION].copy_from_slice(&VERSION.to_le_bytes());
    h[field::KIND].copy_from_slice(&header.kind.0.to_le_bytes());
    h[field::DTYPE].copy_from_slice(&(header.dtype as u16).to_le_bytes());
    h[field::NDIM].copy_from_slice(&u16::from(header.dims.ndim).to_le_bytes());
    for (i, d) in header.dims.dims.iter().enumerate() {
        h[field::DIMS.start + 4 * i..field::DIMS.start + 4 * i + 4]
            .copy_from_slice(&d.to_le_bytes());
    }
    h[field::CALIBRATION].copy_from_slice(&header.calibration.to_le_bytes());
    h[field::MODEL].copy_from_slice(&header.model.to_le_bytes());
    h[field::SCALE].copy_from_slice(&header.scale.to_bits().to_le_bytes());
    h[field::PAYLOAD_OFFSET].copy_from_slice(&(HEADER_LEN as u32).to_le_bytes());
    h[field::PAYLOAD_LEN].copy_from_slice(&(payload.len() as u64).to_le_bytes());
    for (i, v) in header.params.iter().enumerate() {
        h[field::PARAMS.start + 4 * i..field::PARAMS.start + 4 * i + 4]
            .copy_from_slice(&v.to_le_bytes());
    }
    p.copy_from_slice(payload);
    let mut digest = CRC32.digest();
    digest.update(&h[..field::CRC.start]);
    digest.update(p);
    h[field::CRC].copy_from_slice(&digest.finalize().to_le_bytes());
    Ok(total)
}

/// [`encode_into`] a new `Vec` (std).
#[cfg(feature = "std")]
pub fn encode_vec(header: &TableHeader, payload: &[u8]) -> Result<Vec<u8>, TableError> {
    let mut out = vec![0u8; encoded_len(payload.len())];
    encode_into(header, payload, &mut out)?;
    Ok(out)
}

/// Little-endian payload bytes of f32 values (std).
#[cfg(feature = "std")]
pub fn f32_payload(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Little-endian payload bytes of u16 values (std).
#[cfg(feature = "std")]
pub fn u16_payload(v: &[u16]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(dtype: DType, dims: &[u32]) -> TableHeader {
        TableHeader {
            kind: TableKind::EPE,
            dtype,
            dims: Dims::new(dims).unwrap(),
            scale: 1.0,
            calibration: 0x1122_3344_5566_7788,
            model: 0x99aa_bbcc_ddee_ff00,
            params: [1, 2, 3, 4, 5, 6, 7, 8],
        }
    }

    #[repr(C, align(64))]
    struct Buf([u8; 256]);

    fn sample(buf: &mut Buf) -> usize {
        let payload: Vec<u8> = (0..24u32)
            .flat_map(|i| (i as f32 * 0.5).to_le_bytes())
            .collect();
        encode_into(&header(DType::F32, &[4, 6]), &payload, &mut buf.0).unwrap()
    }

    #[test]
    fn round_trip_and_views() {
        let mut buf = Buf([0; 256]);
        let n = sample(&mut buf);
        assert_eq!(n, 128 + 96);
        let t = Table::parse(&buf.0[..n]).unwrap();
        assert_eq!(t.dims(), &[4, 6]);
        assert_eq!(t.header().params, [1, 2, 3, 4, 5, 6, 7, 8]);
        let v = t.as_f32().unwrap();
        assert_eq!(v.len(), 24);
        assert_eq!(v[5], 2.5);
        assert!(matches!(
            t.as_u16(),
            Err(TableError::DtypeMismatch {
                expected: "u16",
                found: "f32"
            })
        ));
        t.expect_kind(TableKind::EPE).unwrap();
        assert!(matches!(
            t.expect_kind(TableKind::REMAP),
            Err(TableError::WrongKind { .. })
        ));
        t.expect_dims(&[Some(4), None]).unwrap();
        assert!(matches!(
            t.expect_dims(&[Some(4), Some(7)]),
            Err(TableError::DimsMismatch { .. })
        ));
        t.expect_calibration(0x1122_3344_5566_7788).unwrap();
        assert_eq!(
            t.expect_model(1),
            Err(TableError::Mismatch {
                field: "model",
                expected: 1,
                found: 0x99aa_bbcc_ddee_ff00
            })
        );
        // CRC is zlib's crc32 (reference value of "123456789").
        assert_eq!(CRC32.checksum(b"123456789"), 0xcbf4_3926);
    }

    #[test]
    fn misaligned_view_is_an_error() {
        #[repr(C, align(64))]
        struct Off([u8; 512]);
        let mut buf = Buf([0; 256]);
        let n = sample(&mut buf);
        let mut off = Off([0; 512]);
        off.0[1..1 + n].copy_from_slice(&buf.0[..n]);
        let t = Table::parse(&off.0[1..1 + n]).unwrap();
        assert!(matches!(
            t.as_f32(),
            Err(TableError::Misaligned { align: 4, .. })
        ));
    }

    #[test]
    fn every_truncation_is_an_error() {
        let mut buf = Buf([0; 256]);
        let n = sample(&mut buf);
        for len in 0..n {
            assert!(Table::parse(&buf.0[..len]).is_err(), "len {len}");
        }
        assert!(matches!(
            Table::parse(&buf.0[..n + 1]),
            Err(TableError::TrailingBytes { .. })
        ));
    }

    #[test]
    fn every_flipped_byte_is_an_error() {
        let mut buf = Buf([0; 256]);
        let n = sample(&mut buf);
        for i in 0..n {
            for mask in [0x01u8, 0x80, 0xff] {
                let mut b = Buf(buf.0);
                b.0[i] ^= mask;
                assert!(Table::parse(&b.0[..n]).is_err(), "byte {i} mask {mask:#x}");
            }
        }
    }

    #[test]
    fn corrupt_but_checksummed_headers_are_errors() {
        // Re-seal the CRC after corrupting a field: the field checks must still catch it.
        let mut buf = Buf([0; 256]);
        let n = sample(&mut buf);
        let reseal = |b: &mut Buf| {
            let mut d = CRC32.digest();
            d.update(&b.0[..124]);
            d.update(&b.0[128..n]);
            b.0[124..128].copy_from_slice(&d.finalize().to_le_bytes());
        };
        let cases: [(usize, u8); 6] = [(12, 99), (14, 0), (14, 5), (16, 5), (28, 1), (48, 0)];
        for (at, val) in cases {
            let mut b = Buf(buf.0);
            b.0[at] = val;
            if at == 48 {
                b.0[48..52].copy_from_slice(&f32::NAN.to_bits().to_le_bytes());
            }
            reseal(&mut b);
            assert!(Table::parse(&b.0[..n]).is_err(), "field at {at} = {val}");
        }
    }
}
