//! Byte layout of a recording: offsets, parse and emit of each block.
//!
//! Everything is little-endian. `docs/recording.md` is the normative description; the
//! offsets here are the same table in code. Parsing never panics: every accessor reads
//! through `get`, and lengths are checked before a block is built.

use crate::frame::PixelFormat;

/// CRC-32/ISO-HDLC (zlib's `crc32`, Python's `zlib.crc32`) over the bytes each block names,
/// [`crate::checksum`]'s slice-by-16 form: several times the byte-wise table's speed on a
/// payload.
pub(crate) use crate::checksum::CRC32_SLICE16 as CRC32;

/// File magic: `\x89F2MREC\n` (PNG-style: the high byte and the newline catch text-mode
/// transfers).
pub const FILE_MAGIC: [u8; 8] = *b"\x89F2MREC\n";
/// The file format version this code writes and reads.
pub const FORMAT_VERSION: u16 = 1;
/// Magic of a frame record.
pub const FRAME_MAGIC: [u8; 4] = *b"F2MF";
/// Magic of the index record written on clean close.
pub const INDEX_MAGIC: [u8; 4] = *b"F2MI";
/// Magic of the 16-byte trailer that ends a cleanly closed file.
pub const TRAILER_MAGIC: [u8; 4] = *b"F2MT";

/// Largest calibration text and largest metadata block (bytes each).
pub const MAX_HEADER_TEXT_LEN: u32 = 1 << 20;
/// Largest frame payload (bytes): a 4K RGB24 frame is 25 MB.
pub const MAX_PAYLOAD_LEN: u32 = 256 << 20;
/// Largest ground-truth block (bytes).
pub const MAX_GT_LEN: u32 = 64 << 10;
/// The widest and tallest frame a recording may declare (a frame's RGB8 buffer is sized
/// from its declared layout before anything is decoded: 4096 x 4096 is 48 MiB).
pub const MAX_FRAME_SIDE_PX: u32 = 4096;

/// File header: fixed part before the two texts.
pub mod header {
    use core::ops::Range;
    pub const MAGIC: Range<usize> = 0..8;
    pub const VERSION: Range<usize> = 8..10;
    pub const FLAGS: Range<usize> = 10..12;
    pub const HEADER_LEN: Range<usize> = 12..16;
    pub const CALIBRATION_LEN: Range<usize> = 16..20;
    pub const METADATA_LEN: Range<usize> = 20..24;
    /// Bytes before the calibration text.
    pub const FIXED_LEN: usize = 24;
    /// Fixed part plus the CRC: the header length with both texts empty.
    pub const MIN_LEN: usize = FIXED_LEN + 4;
}

/// Frame record: fixed header, then payload, ground truth and the record CRC.
pub mod frame {
    use core::ops::Range;
    pub const MAGIC: Range<usize> = 0..4;
    pub const RECORD_LEN: Range<usize> = 4..8;
    pub const FRAME_INDEX: Range<usize> = 8..12;
    pub const V4L2_SEQUENCE: Range<usize> = 12..16;
    pub const TS_CAPTURE_NS: Range<usize> = 16..24;
    pub const PIXEL_FORMAT: Range<usize> = 24..28;
    pub const WIDTH_PX: Range<usize> = 28..32;
    pub const HEIGHT_PX: Range<usize> = 32..36;
    pub const STRIDE_BYTES: Range<usize> = 36..40;
    pub const PAYLOAD_LEN: Range<usize> = 40..44;
    pub const GT_LEN: Range<usize> = 44..48;
    pub const HEADER_CRC: Range<usize> = 48..52;
    /// Bytes of the fixed record header (payload starts here).
    pub const HEADER_LEN: usize = 52;
    /// Smallest record: header and record CRC around an empty payload.
    pub const MIN_RECORD_LEN: usize = HEADER_LEN + 4;
}

/// Index record (clean close) and the trailer after it.
pub mod index {
    use core::ops::Range;
    pub const MAGIC: Range<usize> = 0..4;
    pub const RECORD_LEN: Range<usize> = 4..8;
    pub const FRAME_COUNT: Range<usize> = 8..12;
    pub const RESERVED: Range<usize> = 12..16;
    /// Offsets (u64 each) start here; the CRC follows them.
    pub const OFFSETS: usize = 16;
    pub const TRAILER_LEN: usize = 16;
    pub const TRAILER_INDEX_OFFSET: Range<usize> = 0..8;
    pub const TRAILER_MAGIC: Range<usize> = 8..12;
    pub const TRAILER_CRC: Range<usize> = 12..16;
}

/// Ground-truth block, version 1.
pub mod gt {
    use core::ops::Range;
    pub const VERSION: Range<usize> = 0..2;
    pub const FLAGS: Range<usize> = 2..4;
    pub const SUBJECT_ID: Range<usize> = 4..8;
    pub const BETAS: usize = 8; // [10] f32
    pub const POSE_AXIS_ANGLE: usize = 48; // [24][3] f32
    pub const TRANSL_M: usize = 336; // [3] f32
    pub const JOINTS_IN_CAM_M: usize = 348; // [24][3] f32
    pub const JOINTS_2D_PX: usize = 636; // [24][2] f32
    pub const CAM_FROM_HEAD: usize = 828; // [3][4] f32, row-major
    pub const IN_IMAGE: Range<usize> = 876..880;
    pub const VISIBLE: Range<usize> = 880..884;
    /// Length of a version-1 block.
    pub const V1_LEN: usize = 884;
    pub const VERSION_1: u16 = 1;
}

const _: () = assert!(gt::POSE_AXIS_ANGLE == gt::BETAS + 10 * 4);
const _: () = assert!(gt::TRANSL_M == gt::POSE_AXIS_ANGLE + 24 * 3 * 4);
const _: () = assert!(gt::JOINTS_IN_CAM_M == gt::TRANSL_M + 3 * 4);
const _: () = assert!(gt::JOINTS_2D_PX == gt::JOINTS_IN_CAM_M + 24 * 3 * 4);
const _: () = assert!(gt::CAM_FROM_HEAD == gt::JOINTS_2D_PX + 24 * 2 * 4);
const _: () = assert!(gt::IN_IMAGE.start == gt::CAM_FROM_HEAD + 12 * 4);
const _: () = assert!(gt::V1_LEN == gt::VISIBLE.end);
const _: () = assert!(frame::HEADER_LEN == frame::HEADER_CRC.end);
const _: () = assert!(header::FIXED_LEN == header::METADATA_LEN.end);
// A 64-bit offset table for u32::MAX frames would not fit a u32 record length; the
// writer refuses to index more frames than fit (see `max_indexed_frames`).
const _: () = assert!(index::OFFSETS + 8 * 1000 + 4 < u32::MAX as usize);

/// The most frames an index record can list.
pub const fn max_indexed_frames() -> u32 {
    ((u32::MAX as usize - index::OFFSETS - 4) / 8) as u32
}

#[inline]
pub(crate) fn le_u16(b: &[u8], r: core::ops::Range<usize>) -> Option<u16> {
    b.get(r)
        .and_then(|s| s.try_into().ok())
        .map(u16::from_le_bytes)
}
#[inline]
pub(crate) fn le_u32(b: &[u8], r: core::ops::Range<usize>) -> Option<u32> {
    b.get(r)
        .and_then(|s| s.try_into().ok())
        .map(u32::from_le_bytes)
}
#[inline]
pub(crate) fn le_u64(b: &[u8], r: core::ops::Range<usize>) -> Option<u64> {
    b.get(r)
        .and_then(|s| s.try_into().ok())
        .map(u64::from_le_bytes)
}
#[inline]
pub(crate) fn put(b: &mut [u8], r: core::ops::Range<usize>, v: &[u8]) {
    if let Some(d) = b.get_mut(r) {
        if d.len() == v.len() {
            d.copy_from_slice(v);
        }
    }
}

/// The fixed header of a frame record, as stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RecordHeader {
    pub record_len: u32,
    pub frame_index: u32,
    pub v4l2_sequence: u32,
    pub ts_capture_ns: u64,
    /// V4L2 fourcc, not yet checked against the known formats.
    pub pixel_fourcc: u32,
    pub width_px: u32,
    pub height_px: u32,
    pub stride_bytes: u32,
    pub payload_len: u32,
    pub gt_len: u32,
}

/// Why 52 bytes are not a valid record header.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeaderDefect {
    /// Fewer than [`frame::HEADER_LEN`] bytes.
    Short,
    Magic,
    Crc {
        stored: u32,
        computed: u32,
    },
    /// The CRC holds but the lengths disagree (only a writer bug or a forged file).
    Lengths,
}

impl RecordHeader {
    /// Total record length implied by the payload and ground-truth lengths.
    pub fn implied_len(payload_len: u32, gt_len: u32) -> u64 {
        frame::MIN_RECORD_LEN as u64 + u64::from(payload_len) + u64::from(gt_len)
    }

    /// Parses and checks a record header: magic, header CRC, length consistency and
    /// limits.
    pub fn parse(b: &[u8]) -> Result<Self, HeaderDefect> {
        let b = b.get(..frame::HEADER_LEN).ok_or(HeaderDefect::Short)?;
        if b.get(frame::MAGIC) != Some(&FRAME_MAGIC[..]) {
            return Err(HeaderDefect::Magic);
        }
        let stored = le_u32(b, frame::HEADER_CRC).ok_or(HeaderDefect::Short)?;
        let computed = CRC32.checksum(
            b.get(..frame::HEADER_CRC.start)
                .ok_or(HeaderDefect::Short)?,
        );
        if stored != computed {
            return Err(HeaderDefect::Crc { stored, computed });
        }
        let h = Self::parse_unchecked(b).ok_or(HeaderDefect::Short)?;
        if h.payload_len > MAX_PAYLOAD_LEN
            || h.gt_len > MAX_GT_LEN
            || u64::from(h.record_len) != Self::implied_len(h.payload_len, h.gt_len)
        {
            return Err(HeaderDefect::Lengths);
        }
        Ok(h)
    }

    /// Reads the fields without checking anything.
    pub fn parse_unchecked(b: &[u8]) -> Option<Self> {
        Some(Self {
            record_len: le_u32(b, frame::RECORD_LEN)?,
            frame_index: le_u32(b, frame::FRAME_INDEX)?,
            v4l2_sequence: le_u32(b, frame::V4L2_SEQUENCE)?,
            ts_capture_ns: le_u64(b, frame::TS_CAPTURE_NS)?,
            pixel_fourcc: le_u32(b, frame::PIXEL_FORMAT)?,
            width_px: le_u32(b, frame::WIDTH_PX)?,
            height_px: le_u32(b, frame::HEIGHT_PX)?,
            stride_bytes: le_u32(b, frame::STRIDE_BYTES)?,
            payload_len: le_u32(b, frame::PAYLOAD_LEN)?,
            gt_len: le_u32(b, frame::GT_LEN)?,
        })
    }

    /// Writes the header, CRC included.
    pub fn emit(&self, b: &mut [u8; frame::HEADER_LEN]) {
        put(b, frame::MAGIC, &FRAME_MAGIC);
        put(b, frame::RECORD_LEN, &self.record_len.to_le_bytes());
        put(b, frame::FRAME_INDEX, &self.frame_index.to_le_bytes());
        put(b, frame::V4L2_SEQUENCE, &self.v4l2_sequence.to_le_bytes());
        put(b, frame::TS_CAPTURE_NS, &self.ts_capture_ns.to_le_bytes());
        put(b, frame::PIXEL_FORMAT, &self.pixel_fourcc.to_le_bytes());
        put(b, frame::WIDTH_PX, &self.width_px.to_le_bytes());
        put(b, frame::HEIGHT_PX, &self.height_px.to_le_bytes());
        put(b, frame::STRIDE_BYTES, &self.stride_bytes.to_le_bytes());
        put(b, frame::PAYLOAD_LEN, &self.payload_len.to_le_bytes());
        put(b, frame::GT_LEN, &self.gt_len.to_le_bytes());
        let crc = CRC32.checksum(&b[..frame::HEADER_CRC.start]);
        put(b, frame::HEADER_CRC, &crc.to_le_bytes());
    }
}

/// Flag bits of the ground-truth block.
pub mod gt_flags {
    /// `visible` accounts for occlusion; when clear, `visible == in_image`.
    pub const OCCLUSION_TESTED: u16 = 1 << 0;
    /// `cam_from_head` is this frame's measured or simulated mount; when clear it is NaN.
    pub const MOUNT_KNOWN: u16 = 1 << 1;
}

/// Per-frame ground truth (block version 1). See `docs/recording.md` for frames and units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundTruth {
    /// Block version as stored (1 for blocks this code writes; later versions append fields).
    pub version: u16,
    /// [`gt_flags`] bits.
    pub flags: u16,
    pub subject_id: u32,
    pub betas: [f32; 10],
    /// Axis-angle per SMPL joint, radians; entry 0 the global orientation in the camera frame.
    pub pose_axis_angle: [[f32; 3]; 24],
    /// Body-model root translation in the camera frame, metres.
    pub transl_m: [f32; 3],
    pub joints_in_cam_m: [[f32; 3]; 24],
    /// Fisheye image pixels, top-left-corner origin.
    pub joints_2d_px: [[f32; 2]; 24],
    /// This frame's mount: `p_in_cam = R p_in_head + t`, rows `[R | t]`, metres.
    pub cam_from_head: [[f32; 4]; 3],
    /// Bit `j`: joint `j` projects inside the lens FOV and inside the image.
    pub in_image: u32,
    /// Bit `j`: `in_image` and not occluded (when `OCCLUSION_TESTED`).
    pub visible: u32,
}

impl Default for GroundTruth {
    fn default() -> Self {
        Self {
            version: gt::VERSION_1,
            flags: 0,
            subject_id: 0,
            betas: [0.0; 10],
            pose_axis_angle: [[0.0; 3]; 24],
            transl_m: [0.0; 3],
            joints_in_cam_m: [[0.0; 3]; 24],
            joints_2d_px: [[0.0; 2]; 24],
            cam_from_head: [[f32::NAN; 4]; 3],
            in_image: 0,
            visible: 0,
        }
    }
}

/// Why a ground-truth block does not parse.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GtDefect {
    /// `gt_version` is 0.
    Version(u16),
    /// Shorter than the version-1 layout.
    Short(usize),
}

fn read_f32s<const N: usize>(b: &[u8], at: usize, out: &mut [f32; N]) -> Option<()> {
    let s = b.get(at..at + N * 4)?;
    for (o, c) in out.iter_mut().zip(s.chunks_exact(4)) {
        *o = f32::from_le_bytes(c.try_into().ok()?);
    }
    Some(())
}

fn write_f32s(b: &mut [u8], at: usize, v: impl IntoIterator<Item = f32>) {
    for (k, x) in v.into_iter().enumerate() {
        put(b, at + 4 * k..at + 4 * k + 4, &x.to_le_bytes());
    }
}

impl GroundTruth {
    /// Parses a block of any version >= 1 (fields after the version-1 layout are skipped).
    pub fn parse(b: &[u8]) -> Result<Self, GtDefect> {
        let version = le_u16(b, gt::VERSION).ok_or(GtDefect::Short(b.len()))?;
        if version == 0 {
            return Err(GtDefect::Version(version));
        }
        if b.len() < gt::V1_LEN {
            return Err(GtDefect::Short(b.len()));
        }
        let short = GtDefect::Short(b.len());
        let mut g = GroundTruth {
            version,
            flags: le_u16(b, gt::FLAGS).ok_or(short)?,
            subject_id: le_u32(b, gt::SUBJECT_ID).ok_or(short)?,
            in_image: le_u32(b, gt::IN_IMAGE).ok_or(short)?,
            visible: le_u32(b, gt::VISIBLE).ok_or(short)?,
            ..GroundTruth::default()
        };
        read_f32s(b, gt::BETAS, &mut g.betas).ok_or(short)?;
        read_f32s(b, gt::TRANSL_M, &mut g.transl_m).ok_or(short)?;
        let mut flat72 = [0f32; 72];
        read_f32s(b, gt::POSE_AXIS_ANGLE, &mut flat72).ok_or(short)?;
        unflatten(&flat72, &mut g.pose_axis_angle);
        read_f32s(b, gt::JOINTS_IN_CAM_M, &mut flat72).ok_or(short)?;
        unflatten(&flat72, &mut g.joints_in_cam_m);
        let mut flat48 = [0f32; 48];
        read_f32s(b, gt::JOINTS_2D_PX, &mut flat48).ok_or(short)?;
        unflatten(&flat48, &mut g.joints_2d_px);
        let mut flat12 = [0f32; 12];
        read_f32s(b, gt::CAM_FROM_HEAD, &mut flat12).ok_or(short)?;
        unflatten(&flat12, &mut g.cam_from_head);
        Ok(g)
    }

    /// Writes a version-1 block (the stored `version` is always 1).
    pub fn emit(&self, b: &mut [u8; gt::V1_LEN]) {
        put(b, gt::VERSION, &gt::VERSION_1.to_le_bytes());
        put(b, gt::FLAGS, &self.flags.to_le_bytes());
        put(b, gt::SUBJECT_ID, &self.subject_id.to_le_bytes());
        write_f32s(b, gt::BETAS, self.betas);
        write_f32s(
            b,
            gt::POSE_AXIS_ANGLE,
            self.pose_axis_angle.into_iter().flatten(),
        );
        write_f32s(b, gt::TRANSL_M, self.transl_m);
        write_f32s(
            b,
            gt::JOINTS_IN_CAM_M,
            self.joints_in_cam_m.into_iter().flatten(),
        );
        write_f32s(b, gt::JOINTS_2D_PX, self.joints_2d_px.into_iter().flatten());
        write_f32s(
            b,
            gt::CAM_FROM_HEAD,
            self.cam_from_head.into_iter().flatten(),
        );
        put(b, gt::IN_IMAGE, &self.in_image.to_le_bytes());
        put(b, gt::VISIBLE, &self.visible.to_le_bytes());
    }
}

fn unflatten<const M: usize, const N: usize>(flat: &[f32], out: &mut [[f32; N]; M]) {
    for (row, c) in out.iter_mut().zip(flat.chunks_exact(N)) {
        row.copy_from_slice(c);
    }
}

/// Checks a trailer (the last 16 bytes of a cleanly closed file); gives the index offset.
pub fn parse_trailer(b: &[u8]) -> Option<u64> {
    let b = b.get(..index::TRAILER_LEN)?;
    if b.get(index::TRAILER_MAGIC) != Some(&TRAILER_MAGIC[..]) {
        return None;
    }
    let stored = le_u32(b, index::TRAILER_CRC)?;
    if CRC32.checksum(b.get(..index::TRAILER_CRC.start)?) != stored {
        return None;
    }
    le_u64(b, index::TRAILER_INDEX_OFFSET)
}

/// Emits a trailer pointing at the index record at `index_offset`.
pub fn emit_trailer(index_offset: u64) -> [u8; index::TRAILER_LEN] {
    let mut b = [0u8; index::TRAILER_LEN];
    put(
        &mut b,
        index::TRAILER_INDEX_OFFSET,
        &index_offset.to_le_bytes(),
    );
    put(&mut b, index::TRAILER_MAGIC, &TRAILER_MAGIC);
    let crc = CRC32.checksum(&b[..index::TRAILER_CRC.start]);
    put(&mut b, index::TRAILER_CRC, &crc.to_le_bytes());
    b
}

/// Record length of an index listing `n` frames.
pub fn index_record_len(n: u32) -> u64 {
    index::OFFSETS as u64 + 8 * u64::from(n) + 4
}

/// Checks a complete index record (`b` is exactly the record); gives its frame count.
pub fn check_index(b: &[u8]) -> Option<u32> {
    if b.get(index::MAGIC) != Some(&INDEX_MAGIC[..]) {
        return None;
    }
    let len = le_u32(b, index::RECORD_LEN)?;
    let n = le_u32(b, index::FRAME_COUNT)?;
    if u64::from(len) != index_record_len(n) || b.len() as u64 != u64::from(len) {
        return None;
    }
    let crc_at = b.len().checked_sub(4)?;
    let stored = le_u32(b, crc_at..b.len())?;
    (CRC32.checksum(b.get(..crc_at)?) == stored).then_some(n)
}

/// The `i`-th offset of a checked index record.
pub fn index_offset_at(b: &[u8], i: u32) -> Option<u64> {
    let at = index::OFFSETS + 8 * i as usize;
    le_u64(b, at..at + 8)
}

/// Emits the index record for `offsets` (caller ensures the count fits).
pub fn emit_index(offsets: &[u64], out: &mut Vec<u8>) {
    let n = offsets.len() as u32;
    out.clear();
    out.extend_from_slice(&INDEX_MAGIC);
    out.extend_from_slice(&(index_record_len(n) as u32).to_le_bytes());
    out.extend_from_slice(&n.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    for o in offsets {
        out.extend_from_slice(&o.to_le_bytes());
    }
    let crc = CRC32.checksum(out);
    out.extend_from_slice(&crc.to_le_bytes());
}

/// Pixel format of a checked header, if known.
pub fn pixel_format(h: &RecordHeader) -> Option<PixelFormat> {
    PixelFormat::from_fourcc(h.pixel_fourcc)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_emit_parse_round_trip() {
        let h = RecordHeader {
            record_len: RecordHeader::implied_len(8, 0) as u32,
            frame_index: 7,
            v4l2_sequence: 9,
            ts_capture_ns: 123_456_789,
            pixel_fourcc: PixelFormat::Grey.fourcc(),
            width_px: 4,
            height_px: 2,
            stride_bytes: 4,
            payload_len: 8,
            gt_len: 0,
        };
        let mut b = [0u8; frame::HEADER_LEN];
        h.emit(&mut b);
        assert_eq!(&b[..4], b"F2MF");
        assert_eq!(&b[24..28], b"GREY");
        assert_eq!(RecordHeader::parse(&b), Ok(h));
        b[9] ^= 1;
        assert!(matches!(
            RecordHeader::parse(&b),
            Err(HeaderDefect::Crc { .. })
        ));
        assert_eq!(RecordHeader::parse(&b[..51]), Err(HeaderDefect::Short));
    }

    #[test]
    fn gt_round_trip_and_versions() {
        let mut g = GroundTruth {
            subject_id: 3,
            flags: gt_flags::MOUNT_KNOWN,
            visible: 5,
            in_image: 7,
            ..Default::default()
        };
        g.pose_axis_angle[23][2] = 1.5;
        g.joints_2d_px[4][1] = -2.0;
        g.cam_from_head = [
            [1.0, 0.0, 0.0, 0.1],
            [0.0, 1.0, 0.0, 0.2],
            [0.0, 0.0, 1.0, 0.3],
        ];
        let mut b = [0u8; gt::V1_LEN];
        g.emit(&mut b);
        assert_eq!(GroundTruth::parse(&b), Ok(g));
        // A later version with more bytes still reads its version-1 prefix.
        let mut v2 = b.to_vec();
        v2[0] = 2;
        v2.extend_from_slice(&[0xAA; 16]);
        assert_eq!(GroundTruth::parse(&v2).map(|x| x.subject_id), Ok(3));
        assert_eq!(GroundTruth::parse(&b[..100]), Err(GtDefect::Short(100)));
        b[0] = 0;
        assert_eq!(GroundTruth::parse(&b), Err(GtDefect::Version(0)));
    }

    #[test]
    fn index_and_trailer() {
        let mut v = Vec::new();
        emit_index(&[100, 200], &mut v);
        assert_eq!(v.len() as u64, index_record_len(2));
        assert_eq!(check_index(&v), Some(2));
        assert_eq!(index_offset_at(&v, 1), Some(200));
        v[17] ^= 1;
        assert_eq!(check_index(&v), None);
        assert_eq!(parse_trailer(&emit_trailer(42)), Some(42));
        let mut t = emit_trailer(42);
        t[0] = 1;
        assert_eq!(parse_trailer(&t), None);
    }
}
