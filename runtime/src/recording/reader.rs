//! Opening a recording (index footer or header scan) and reading frames from it.

use std::fs::File;
use std::io::{self, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use super::wire::{
    self, frame, header, index, le_u16, le_u32, GroundTruth, GtDefect, HeaderDefect, RecordHeader,
    CRC32, FILE_MAGIC, FORMAT_VERSION, FRAME_MAGIC, INDEX_MAGIC, MAX_HEADER_TEXT_LEN,
};
use super::Header;
use crate::frame::{FrameLayout, LayoutError, PixelFormat};

/// Why [`Reader::open`] failed: the file header is unusable, or the frame sequence is
/// inconsistent in a way no crash produces.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
    #[error("{}: file header: expected at least {needed} bytes, the file has {file_len}", path.display())]
    Truncated {
        path: PathBuf,
        file_len: u64,
        needed: u64,
    },
    #[error("{}: header field `{field}`: expected {expected}, found {found}", path.display())]
    Header {
        path: PathBuf,
        field: &'static str,
        expected: String,
        found: String,
    },
    #[error("{}: header_crc: stored {stored_crc:#010x}, computed {computed_crc:#010x} over bytes 0..{covered}", path.display())]
    HeaderCrc {
        path: PathBuf,
        stored_crc: u32,
        computed_crc: u32,
        covered: u32,
    },
    #[error("{}: record at byte {offset}, field `frame_index`: expected {expected}, found {found}", path.display())]
    FrameIndex {
        path: PathBuf,
        offset: u64,
        expected: String,
        found: u32,
    },
}

/// Why one frame could not be read. The other frames are unaffected.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    #[error("{}: frame {index}: {source}", path.display())]
    Io {
        path: PathBuf,
        index: u32,
        source: io::Error,
    },
    #[error("{}: frame {index}: expected an index below frame_count {frame_count}", path.display())]
    OutOfRange {
        path: PathBuf,
        index: u32,
        frame_count: u32,
    },
    #[error("{}: frame {index} at byte {offset}: `{field}` mismatch: stored {stored_crc:#010x}, computed {computed_crc:#010x}", path.display())]
    Corrupt {
        path: PathBuf,
        index: u32,
        offset: u64,
        field: &'static str,
        stored_crc: u32,
        computed_crc: u32,
    },
    #[error("{}: frame {index} at byte {offset}: field `{field}`: expected {expected}, found {found}", path.display())]
    Field {
        path: PathBuf,
        index: u32,
        offset: u64,
        field: &'static str,
        expected: String,
        found: String,
    },
    #[error("{}: frame {index} at byte {offset}: {source}", path.display())]
    Layout {
        path: PathBuf,
        index: u32,
        offset: u64,
        source: LayoutError,
    },
}

impl FrameError {
    /// True for damage confined to this frame (checksum, field or layout errors), false
    /// for I/O errors and bad indices.
    pub fn is_corrupt_frame(&self) -> bool {
        matches!(
            self,
            Self::Corrupt { .. } | Self::Field { .. } | Self::Layout { .. }
        )
    }
}

/// Where and why the file ends before a complete record.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TruncatedTail {
    /// First byte of the torn record; everything before it is intact.
    pub offset: u64,
    pub file_len: u64,
    pub reason: TailReason,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TailReason {
    /// Fewer bytes than a record header.
    CutHeader,
    /// The header is intact but promises `record_len` bytes.
    CutRecord { record_len: u32 },
    /// An index footer that was being written on close.
    CutIndex,
    /// Bytes that do not start any valid record, up to the end of the file.
    Garbage,
}

impl core::fmt::Display for TruncatedTail {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "truncated tail at byte {} of {}: ",
            self.offset, self.file_len
        )?;
        match self.reason {
            TailReason::CutHeader => write!(f, "record header cut short"),
            TailReason::CutRecord { record_len } => write!(
                f,
                "record of {record_len} bytes cut after {}",
                self.file_len.saturating_sub(self.offset)
            ),
            TailReason::CutIndex => write!(f, "index footer cut short"),
            TailReason::Garbage => write!(f, "no valid record header after it"),
        }
    }
}

/// Bytes between valid records that hold no valid record header.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DamagedRegion {
    pub offset: u64,
    pub len: u64,
    /// First frame index lost in the region (frames `first_frame..first_frame + frames`).
    pub first_frame: u32,
    /// Frames whose headers lay there; 0 for junk between two consecutive frames.
    pub frames: u32,
}

/// What [`Reader::open`] found.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct OpenReport {
    pub file_len: u64,
    /// Opened from a valid index footer (O(1)) rather than by scanning record headers.
    pub indexed: bool,
    /// Why a present footer was not used.
    pub index_ignored: Option<&'static str>,
    pub truncated_tail: Option<TruncatedTail>,
    /// Header-damaged regions found by the scan (payload damage shows only on read).
    pub damaged: Vec<DamagedRegion>,
    /// End of the last complete record: where an appending writer resumes.
    pub frames_end: u64,
}

/// Per-frame header values (everything but payload and ground truth).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameMeta {
    pub index: u32,
    /// Byte offset of the record in the file.
    pub offset: u64,
    pub record_len: u32,
    pub v4l2_sequence: u32,
    /// `CLOCK_MONOTONIC` at capture, nanoseconds.
    pub ts_capture_ns: u64,
    pub layout: FrameLayout,
    pub payload_len: u32,
    pub gt_len: u32,
}

/// One frame read into a caller buffer.
#[derive(Clone, Copy, Debug)]
pub struct FrameRef<'b> {
    pub meta: FrameMeta,
    /// The bytes as captured.
    pub payload: &'b [u8],
    pub ground_truth: Option<GroundTruth>,
}

/// A recording opened for reading: random access by frame index, and sequential reads.
pub struct Reader<R = File> {
    src: R,
    path: PathBuf,
    header: Header,
    offsets: Vec<u64>,
    report: OpenReport,
    /// Frames live in `[header_len, data_end)`.
    data_end: u64,
}

impl Reader<File> {
    /// Opens a recording file: from its index footer when valid, otherwise by scanning
    /// record headers (seeking past payloads).
    pub fn open(path: impl AsRef<Path>) -> Result<Self, OpenError> {
        let path = path.as_ref();
        let file = File::open(path).map_err(|source| OpenError::Io {
            path: path.into(),
            source,
        })?;
        Self::from_reader(file, path)
    }
}

/// Reads up to `buf.len()` bytes at `offset`; fewer only at end of file.
fn read_at<R: Read + Seek>(src: &mut R, offset: u64, buf: &mut [u8]) -> io::Result<usize> {
    src.seek(SeekFrom::Start(offset))?;
    let mut n = 0;
    while n < buf.len() {
        match src.read(buf.get_mut(n..).unwrap_or(&mut [])) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// What a resync found.
enum Found {
    Frame(RecordHeader),
    Index(u32),
}

impl<R: Read + Seek> Reader<R> {
    /// Opens a recording from any seekable source; `name` is used in errors.
    pub fn from_reader(mut src: R, name: impl AsRef<Path>) -> Result<Self, OpenError> {
        let path: PathBuf = name.as_ref().into();
        let io_err = |source| OpenError::Io {
            path: path.clone(),
            source,
        };
        let file_len = src.seek(SeekFrom::End(0)).map_err(io_err)?;
        let header = parse_file_header(&mut src, &path, file_len)?;
        let mut r = Reader {
            src,
            path,
            header,
            offsets: Vec::new(),
            report: OpenReport {
                file_len,
                ..OpenReport::default()
            },
            data_end: file_len,
        };
        match r.try_index() {
            Ok(Ok(())) => return Ok(r),
            Ok(Err(reason)) => r.report.index_ignored = reason,
            Err(source) => {
                return Err(OpenError::Io {
                    path: r.path,
                    source,
                })
            }
        }
        r.scan()?;
        Ok(r)
    }

    /// Uses the footer if it is valid. `Ok(Err(None))`: no footer; `Ok(Err(Some))`: a
    /// footer that is not usable.
    fn try_index(&mut self) -> io::Result<Result<(), Option<&'static str>>> {
        let end = self.report.file_len;
        let start = u64::from(self.header.header_len);
        let min = start + wire::index_record_len(0) + index::TRAILER_LEN as u64;
        if end < min {
            return Ok(Err(None));
        }
        let mut t = [0u8; index::TRAILER_LEN];
        let trailer_at = end - index::TRAILER_LEN as u64;
        if read_at(&mut self.src, trailer_at, &mut t)? != t.len() {
            return Ok(Err(None));
        }
        let Some(index_at) = wire::parse_trailer(&t) else {
            return Ok(Err(None));
        };
        if index_at < start || index_at >= trailer_at {
            return Ok(Err(Some("trailer points outside the frames")));
        }
        let len = trailer_at - index_at;
        // Check the stated count against the space before reading the record, so a
        // forged trailer cannot make us allocate more than 8 bytes per 56 of frames.
        let mut fixed = [0u8; index::OFFSETS];
        if read_at(&mut self.src, index_at, &mut fixed)? != fixed.len() {
            return Ok(Err(Some("index record unreadable")));
        }
        let n = le_u32(&fixed, index::FRAME_COUNT).unwrap_or(0);
        if wire::index_record_len(n) != len
            || u64::from(n) * frame::MIN_RECORD_LEN as u64 > index_at - start
        {
            return Ok(Err(Some("index frame_count disagrees with the file size")));
        }
        let mut rec = vec![0u8; len as usize];
        if read_at(&mut self.src, index_at, &mut rec)? != rec.len() {
            return Ok(Err(Some("index record unreadable")));
        }
        let Some(n) = wire::check_index(&rec) else {
            return Ok(Err(Some("index record fails its CRC or length check")));
        };
        let mut offsets = Vec::with_capacity(n as usize);
        let mut prev = start;
        for i in 0..n {
            let Some(o) = wire::index_offset_at(&rec, i) else {
                return Ok(Err(Some("index record too short")));
            };
            if o < prev || o + frame::MIN_RECORD_LEN as u64 > index_at {
                return Ok(Err(Some("index offsets out of order or out of the file")));
            }
            offsets.push(o);
            prev = o;
        }
        self.offsets = offsets;
        self.data_end = index_at;
        self.report.indexed = true;
        self.report.frames_end = index_at;
        Ok(Ok(()))
    }

    fn scan(&mut self) -> Result<(), OpenError> {
        let end = self.report.file_len;
        let mut pos = u64::from(self.header.header_len);
        let mut hb = [0u8; frame::HEADER_LEN];
        let mut scratch = Vec::new();
        self.offsets.clear();
        self.report.frames_end = end;
        while pos < end {
            let n = read_at(&mut self.src, pos, &mut hb).map_err(|e| self.io(e))?;
            let magic = hb.get(..4).unwrap_or(&[]);
            if n < 4 {
                return self.tail(pos, TailReason::CutHeader);
            }
            if magic == FRAME_MAGIC {
                if n < frame::HEADER_LEN {
                    return self.tail(pos, TailReason::CutHeader);
                }
                if let Ok(h) = RecordHeader::parse(&hb) {
                    if pos + u64::from(h.record_len) > end {
                        return self.tail(
                            pos,
                            TailReason::CutRecord {
                                record_len: h.record_len,
                            },
                        );
                    }
                    self.accept(pos, &h)?;
                    pos += u64::from(h.record_len);
                    continue;
                }
            } else if magic == INDEX_MAGIC {
                if n < 8 {
                    return self.tail(pos, TailReason::CutIndex);
                }
                let len = u64::from(le_u32(&hb, index::RECORD_LEN).unwrap_or(0));
                if pos + len > end {
                    return self.tail(pos, TailReason::CutIndex);
                }
                if let Some(count) = self
                    .index_at(pos, len, &mut scratch)
                    .map_err(|e| self.io(e))?
                {
                    if count != self.frame_count() {
                        return Err(OpenError::FrameIndex {
                            path: self.path.clone(),
                            offset: pos,
                            expected: format!("an index of {} frames", self.frame_count()),
                            found: count,
                        });
                    }
                    let after = pos + len;
                    let trailer_end = after + index::TRAILER_LEN as u64;
                    if trailer_end > end {
                        return self.tail(pos, TailReason::CutIndex);
                    }
                    let mut t = [0u8; index::TRAILER_LEN];
                    read_at(&mut self.src, after, &mut t).map_err(|e| self.io(e))?;
                    if wire::parse_trailer(&t) == Some(pos) {
                        if trailer_end == end {
                            // A footer the fast path did not take (it cannot fail then,
                            // but stay correct): frames end before it.
                            self.report.frames_end = pos;
                            self.data_end = pos;
                            return Ok(());
                        }
                        pos = trailer_end; // a stale footer inside the file: skip it
                    } else {
                        pos = after; // an index without trailer: skip it
                    }
                    continue;
                }
            }
            // Damaged bytes: find the next valid record.
            match self.resync(pos + 1, &mut scratch).map_err(|e| self.io(e))? {
                Some((q, found)) => {
                    let next_index = match found {
                        Found::Frame(h) => h.frame_index,
                        Found::Index(count) => count,
                    };
                    self.lose_frames(pos, q, next_index)?;
                    pos = q;
                }
                None => {
                    // Nothing valid follows. A record whose stated length reaches the end
                    // exactly is a complete last frame with damage; anything else is a
                    // torn write.
                    let stated =
                        RecordHeader::parse_unchecked(&hb).map(|h| u64::from(h.record_len));
                    let complete =
                        stated == Some(end - pos) && end - pos >= frame::MIN_RECORD_LEN as u64;
                    if n == frame::HEADER_LEN && magic == FRAME_MAGIC && complete {
                        self.lose_frames(pos, end, self.frame_count().saturating_add(1))?;
                        return Ok(());
                    }
                    return self.tail(pos, TailReason::Garbage);
                }
            }
        }
        Ok(())
    }

    fn io(&self, source: io::Error) -> OpenError {
        OpenError::Io {
            path: self.path.clone(),
            source,
        }
    }

    fn tail(&mut self, offset: u64, reason: TailReason) -> Result<(), OpenError> {
        self.report.truncated_tail = Some(TruncatedTail {
            offset,
            file_len: self.report.file_len,
            reason,
        });
        self.report.frames_end = offset;
        self.data_end = offset;
        Ok(())
    }

    fn accept(&mut self, pos: u64, h: &RecordHeader) -> Result<(), OpenError> {
        let expected = self.frame_count();
        if h.frame_index != expected {
            return Err(OpenError::FrameIndex {
                path: self.path.clone(),
                offset: pos,
                expected: expected.to_string(),
                found: h.frame_index,
            });
        }
        self.offsets.push(pos);
        Ok(())
    }

    /// Records the damaged region `[from, to)` in which the headers of the frames before
    /// `next_index` lay.
    fn lose_frames(&mut self, from: u64, to: u64, next_index: u32) -> Result<(), OpenError> {
        let first = self.frame_count();
        let max_lost = (to - from) / frame::MIN_RECORD_LEN as u64;
        if next_index < first || u64::from(next_index - first) > max_lost {
            return Err(OpenError::FrameIndex {
                path: self.path.clone(),
                offset: to,
                expected: format!("{first}..={}", u64::from(first) + max_lost),
                found: next_index,
            });
        }
        let lost = next_index - first;
        self.offsets
            .extend(core::iter::repeat_n(from, lost as usize));
        self.report.damaged.push(DamagedRegion {
            offset: from,
            len: to - from,
            first_frame: first,
            frames: lost,
        });
        Ok(())
    }

    /// A complete, valid index record of `len` bytes at `pos`: its frame count.
    fn index_at(&mut self, pos: u64, len: u64, scratch: &mut Vec<u8>) -> io::Result<Option<u32>> {
        if len < wire::index_record_len(0) || pos + len > self.report.file_len {
            return Ok(None);
        }
        // At most one listed frame per 56 bytes before the index (bounds the read).
        let room =
            pos.saturating_sub(u64::from(self.header.header_len)) / frame::MIN_RECORD_LEN as u64;
        if len > wire::index_record_len(u32::try_from(room).unwrap_or(u32::MAX)) {
            return Ok(None);
        }
        scratch.clear();
        scratch.resize(len as usize, 0);
        if read_at(&mut self.src, pos, scratch)? != scratch.len() {
            return Ok(None);
        }
        Ok(wire::check_index(scratch))
    }

    /// The first offset at or after `from` where a valid frame header or index record
    /// starts. Reads in chunks: never the whole file.
    fn resync(&mut self, from: u64, scratch: &mut Vec<u8>) -> io::Result<Option<(u64, Found)>> {
        const CHUNK: usize = 64 << 10;
        let end = self.report.file_len;
        let mut chunk = vec![0u8; CHUNK];
        let mut base = from;
        while base + 4 <= end {
            let n = read_at(&mut self.src, base, &mut chunk)?;
            let window = chunk.get(..n).unwrap_or(&[]);
            for (k, w) in window.windows(4).enumerate() {
                if w != FRAME_MAGIC && w != INDEX_MAGIC {
                    continue;
                }
                let q = base + k as u64;
                let mut hb = [0u8; frame::HEADER_LEN];
                let got = read_at(&mut self.src, q, &mut hb)?;
                if w == FRAME_MAGIC {
                    if let Ok(h) = RecordHeader::parse(hb.get(..got).unwrap_or(&[])) {
                        return Ok(Some((q, Found::Frame(h))));
                    }
                } else if got >= 8 {
                    let len = u64::from(le_u32(&hb, index::RECORD_LEN).unwrap_or(0));
                    if let Some(count) = self.index_at(q, len, scratch)? {
                        return Ok(Some((q, Found::Index(count))));
                    }
                }
            }
            if n < CHUNK {
                break;
            }
            base += (n - 3) as u64; // overlap so a magic across chunks is seen
        }
        Ok(None)
    }

    /// The file header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// The lens calibration as stored (TOML text).
    pub fn calibration_toml(&self) -> &str {
        &self.header.calibration_toml
    }

    /// What opening found: index use, torn tail, damaged regions.
    pub fn report(&self) -> &OpenReport {
        &self.report
    }

    /// The name used in errors.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Number of frames, readable or not (damaged ones give errors from `read_frame`).
    pub fn frame_count(&self) -> u32 {
        self.offsets.len() as u32
    }

    /// Byte offsets of every frame record, by frame index.
    pub fn offsets(&self) -> &[u64] {
        &self.offsets
    }

    fn ferr_field(
        &self,
        index: u32,
        offset: u64,
        field: &'static str,
        expected: impl ToString,
        found: impl ToString,
    ) -> FrameError {
        FrameError::Field {
            path: self.path.clone(),
            index,
            offset,
            field,
            expected: expected.to_string(),
            found: found.to_string(),
        }
    }

    /// Reads and checks frame `index`'s record header (no payload read, no allocation).
    pub fn read_meta(&mut self, index: u32) -> Result<FrameMeta, FrameError> {
        let mut hb = [0u8; frame::HEADER_LEN];
        self.read_header(index, &mut hb).map(|(m, _)| m)
    }

    fn read_header(
        &mut self,
        index: u32,
        hb: &mut [u8; frame::HEADER_LEN],
    ) -> Result<(FrameMeta, RecordHeader), FrameError> {
        let Some(&offset) = self.offsets.get(index as usize) else {
            return Err(FrameError::OutOfRange {
                path: self.path.clone(),
                index,
                frame_count: self.frame_count(),
            });
        };
        let avail = self.data_end.saturating_sub(offset);
        let want = (frame::HEADER_LEN as u64).min(avail) as usize;
        let got = read_at(&mut self.src, offset, hb.get_mut(..want).unwrap_or(&mut [])).map_err(
            |source| FrameError::Io {
                path: self.path.clone(),
                index,
                source,
            },
        )?;
        let h = match RecordHeader::parse(hb.get(..got).unwrap_or(&[])) {
            Ok(h) => h,
            Err(HeaderDefect::Short) => {
                return Err(self.ferr_field(
                    index,
                    offset,
                    "record header",
                    format!("{} bytes", frame::HEADER_LEN),
                    format!("{got} bytes"),
                ));
            }
            Err(HeaderDefect::Magic | HeaderDefect::Crc { .. }) => {
                let stored_crc = le_u32(hb, frame::HEADER_CRC).unwrap_or(0);
                let computed_crc = CRC32.checksum(hb.get(..frame::HEADER_CRC.start).unwrap_or(&[]));
                return Err(FrameError::Corrupt {
                    path: self.path.clone(),
                    index,
                    offset,
                    field: "header_crc",
                    stored_crc,
                    computed_crc,
                });
            }
            Err(HeaderDefect::Lengths) => {
                let h = RecordHeader::parse_unchecked(hb);
                let (stated, implied) = h
                    .map(|h| {
                        (
                            h.record_len,
                            RecordHeader::implied_len(h.payload_len, h.gt_len),
                        )
                    })
                    .unwrap_or((0, 0));
                return Err(self.ferr_field(
                    index,
                    offset,
                    "record_len",
                    format!(
                        "{implied} (56 + payload_len + gt_len, payload_len <= {}, gt_len <= {})",
                        wire::MAX_PAYLOAD_LEN,
                        wire::MAX_GT_LEN
                    ),
                    stated,
                ));
            }
        };
        if h.frame_index != index {
            return Err(self.ferr_field(index, offset, "frame_index", index, h.frame_index));
        }
        if u64::from(h.record_len) > avail {
            return Err(self.ferr_field(
                index,
                offset,
                "record_len",
                format!("at most {avail} (bytes left before the end of the frames)"),
                h.record_len,
            ));
        }
        let Some(pixel_format) = PixelFormat::from_fourcc(h.pixel_fourcc) else {
            let b = h.pixel_fourcc.to_le_bytes();
            return Err(self.ferr_field(
                index,
                offset,
                "pixel_format",
                "YUYV, GREY, RGB3 or MJPG",
                format!("{:?}", String::from_utf8_lossy(&b)),
            ));
        };
        for (field, v) in [("width_px", h.width_px), ("height_px", h.height_px)] {
            if v == 0 || v > wire::MAX_FRAME_SIDE_PX {
                return Err(self.ferr_field(
                    index,
                    offset,
                    field,
                    format!("1..={} pixels", wire::MAX_FRAME_SIDE_PX),
                    v,
                ));
            }
        }
        let layout = FrameLayout {
            pixel_format,
            width_px: h.width_px,
            height_px: h.height_px,
            stride_bytes: h.stride_bytes,
        };
        layout
            .check(h.payload_len as usize)
            .map_err(|source| FrameError::Layout {
                path: self.path.clone(),
                index,
                offset,
                source,
            })?;
        let meta = FrameMeta {
            index,
            offset,
            record_len: h.record_len,
            v4l2_sequence: h.v4l2_sequence,
            ts_capture_ns: h.ts_capture_ns,
            layout,
            payload_len: h.payload_len,
            gt_len: h.gt_len,
        };
        Ok((meta, h))
    }

    /// Reads frame `index` into `buf` (resized to the record; no allocation once its
    /// capacity suffices) and checks its CRC.
    pub fn read_frame<'b>(
        &mut self,
        index: u32,
        buf: &'b mut Vec<u8>,
    ) -> Result<FrameRef<'b>, FrameError> {
        let (meta, ground_truth) = self.load(index, buf)?;
        let start = frame::HEADER_LEN;
        let payload = buf
            .get(start..start + meta.payload_len as usize)
            .unwrap_or(&[]);
        Ok(FrameRef {
            meta,
            payload,
            ground_truth,
        })
    }

    fn load(
        &mut self,
        index: u32,
        buf: &mut Vec<u8>,
    ) -> Result<(FrameMeta, Option<GroundTruth>), FrameError> {
        let mut hb = [0u8; frame::HEADER_LEN];
        let (meta, _) = self.read_header(index, &mut hb)?;
        let len = meta.record_len as usize;
        buf.clear();
        buf.resize(len, 0);
        let body_at = meta.offset + frame::HEADER_LEN as u64;
        let (head, body) = buf.split_at_mut(frame::HEADER_LEN.min(len));
        head.copy_from_slice(hb.get(..head.len()).unwrap_or(&[]));
        let got = read_at(&mut self.src, body_at, body).map_err(|source| FrameError::Io {
            path: self.path.clone(),
            index,
            source,
        })?;
        if got != body.len() {
            return Err(self.ferr_field(
                index,
                meta.offset,
                "record_len",
                format!("{len} bytes in the file"),
                format!("{} bytes", got + frame::HEADER_LEN),
            ));
        }
        let crc_at = len - 4;
        let stored_crc = le_u32(buf, crc_at..len).unwrap_or(0);
        let computed_crc = CRC32.checksum(buf.get(..crc_at).unwrap_or(&[]));
        if stored_crc != computed_crc {
            return Err(FrameError::Corrupt {
                path: self.path.clone(),
                index,
                offset: meta.offset,
                field: "record_crc",
                stored_crc,
                computed_crc,
            });
        }
        let gt_at = frame::HEADER_LEN + meta.payload_len as usize;
        let ground_truth = if meta.gt_len == 0 {
            None
        } else {
            let block = buf.get(gt_at..gt_at + meta.gt_len as usize).unwrap_or(&[]);
            match GroundTruth::parse(block) {
                Ok(g) => Some(g),
                Err(GtDefect::Version(v)) => {
                    return Err(self.ferr_field(index, meta.offset, "gt_version", "1 or later", v))
                }
                Err(GtDefect::Short(n)) => {
                    return Err(self.ferr_field(
                        index,
                        meta.offset,
                        "gt_len",
                        format!("at least {} for gt_version 1", wire::gt::V1_LEN),
                        n,
                    ))
                }
            }
        };
        Ok((meta, ground_truth))
    }

    /// Sequential reads of every frame into one reused buffer.
    pub fn frames(&mut self, skip_corrupt: bool) -> Frames<'_, R> {
        Frames {
            reader: self,
            buf: Vec::new(),
            next: 0,
            skip_corrupt,
            skipped: 0,
        }
    }

    /// Iterator over every frame's header values.
    pub fn metas(&mut self) -> impl Iterator<Item = Result<FrameMeta, FrameError>> + '_ {
        (0..self.frame_count()).map(move |i| self.read_meta(i))
    }
}

/// A streaming iterator over frames (`next_frame` lends the reused buffer).
pub struct Frames<'r, R> {
    reader: &'r mut Reader<R>,
    buf: Vec<u8>,
    next: u32,
    skip_corrupt: bool,
    skipped: u32,
}

impl<R: Read + Seek> Frames<'_, R> {
    /// The next frame, or its error. With `skip_corrupt`, frames with checksum, field or
    /// layout errors are skipped and counted in [`Frames::skipped`]; I/O errors are
    /// always returned.
    pub fn next_frame(&mut self) -> Option<Result<FrameRef<'_>, FrameError>> {
        loop {
            if self.next >= self.reader.frame_count() {
                return None;
            }
            let i = self.next;
            self.next += 1;
            match self.reader.load(i, &mut self.buf) {
                Ok((meta, ground_truth)) => {
                    let s = frame::HEADER_LEN;
                    let payload = self
                        .buf
                        .get(s..s + meta.payload_len as usize)
                        .unwrap_or(&[]);
                    return Some(Ok(FrameRef {
                        meta,
                        payload,
                        ground_truth,
                    }));
                }
                Err(e) if self.skip_corrupt && e.is_corrupt_frame() => self.skipped += 1,
                Err(e) => return Some(Err(e)),
            }
        }
    }

    /// Frames skipped as corrupt so far.
    pub fn skipped(&self) -> u32 {
        self.skipped
    }
}

fn herr(
    path: &Path,
    field: &'static str,
    expected: impl ToString,
    found: impl ToString,
) -> OpenError {
    OpenError::Header {
        path: path.into(),
        field,
        expected: expected.to_string(),
        found: found.to_string(),
    }
}

fn parse_file_header<R: Read + Seek>(
    src: &mut R,
    path: &Path,
    file_len: u64,
) -> Result<Header, OpenError> {
    let io_err = |source| OpenError::Io {
        path: path.into(),
        source,
    };
    let mut fixed = [0u8; header::FIXED_LEN];
    let got = read_at(src, 0, &mut fixed).map_err(io_err)?;
    if got < FILE_MAGIC.len() || fixed.get(header::MAGIC) != Some(&FILE_MAGIC[..]) {
        let found = fixed.get(..got.min(8)).unwrap_or(&[]);
        return Err(herr(
            path,
            "magic",
            format!("{:?}", String::from_utf8_lossy(&FILE_MAGIC)),
            format!("{:?}", String::from_utf8_lossy(found)),
        ));
    }
    if got < header::FIXED_LEN {
        return Err(OpenError::Truncated {
            path: path.into(),
            file_len,
            needed: header::MIN_LEN as u64,
        });
    }
    let version = le_u16(&fixed, header::VERSION).unwrap_or(0);
    if version != FORMAT_VERSION {
        return Err(herr(path, "version", FORMAT_VERSION, version));
    }
    let header_len = le_u32(&fixed, header::HEADER_LEN).unwrap_or(0);
    let calib_len = le_u32(&fixed, header::CALIBRATION_LEN).unwrap_or(0);
    let meta_len = le_u32(&fixed, header::METADATA_LEN).unwrap_or(0);
    if calib_len > MAX_HEADER_TEXT_LEN {
        return Err(herr(
            path,
            "calibration_len",
            format!("at most {MAX_HEADER_TEXT_LEN}"),
            calib_len,
        ));
    }
    if meta_len > MAX_HEADER_TEXT_LEN {
        return Err(herr(
            path,
            "metadata_len",
            format!("at most {MAX_HEADER_TEXT_LEN}"),
            meta_len,
        ));
    }
    let implied = header::MIN_LEN as u64 + u64::from(calib_len) + u64::from(meta_len);
    if u64::from(header_len) != implied {
        return Err(herr(
            path,
            "header_len",
            format!("{implied} (28 + calibration_len + metadata_len)"),
            header_len,
        ));
    }
    if file_len < implied {
        return Err(OpenError::Truncated {
            path: path.into(),
            file_len,
            needed: implied,
        });
    }
    let mut all = vec![0u8; header_len as usize];
    if read_at(src, 0, &mut all).map_err(io_err)? != all.len() {
        return Err(OpenError::Truncated {
            path: path.into(),
            file_len,
            needed: implied,
        });
    }
    let crc_at = all.len() - 4;
    let stored_crc = le_u32(&all, crc_at..all.len()).unwrap_or(0);
    let computed_crc = CRC32.checksum(all.get(..crc_at).unwrap_or(&[]));
    if stored_crc != computed_crc {
        return Err(OpenError::HeaderCrc {
            path: path.into(),
            stored_crc,
            computed_crc,
            covered: crc_at as u32,
        });
    }
    let c0 = header::FIXED_LEN;
    let c1 = c0 + calib_len as usize;
    let calibration_toml = std::str::from_utf8(all.get(c0..c1).unwrap_or(&[]))
        .map_err(|e| {
            herr(
                path,
                "calibration",
                "UTF-8 TOML text",
                format!("invalid UTF-8 at byte {}", c0 + e.valid_up_to()),
            )
        })?
        .to_owned();
    let metadata = parse_metadata(all.get(c1..crc_at).unwrap_or(&[]), c1)
        .map_err(|(field, expected, found)| herr(path, field, expected, found))?;
    Ok(Header {
        version,
        header_len,
        calibration_toml,
        metadata,
    })
}

type MetaDefect = (&'static str, String, String);

fn parse_metadata(mut b: &[u8], base: usize) -> Result<Vec<(String, String)>, MetaDefect> {
    let mut out = Vec::new();
    let total = b.len();
    while !b.is_empty() {
        let at = base + total - b.len();
        let bad = |field, expected: &str| (field, expected.to_owned(), format!("byte {at}"));
        let key_len = le_u16(b, 0..2).ok_or_else(|| bad("metadata key_len", "2 bytes"))? as usize;
        let key = b
            .get(2..2 + key_len)
            .ok_or_else(|| bad("metadata key", "key_len bytes inside metadata"))?;
        let val_len = le_u32(b, 2 + key_len..6 + key_len)
            .ok_or_else(|| bad("metadata value_len", "4 bytes"))? as usize;
        let v0 = 6 + key_len;
        let val = b
            .get(v0..v0 + val_len)
            .ok_or_else(|| bad("metadata value", "value_len bytes inside metadata"))?;
        let key = std::str::from_utf8(key).map_err(|_| bad("metadata key", "UTF-8"))?;
        if key.is_empty() {
            return Err(bad("metadata key", "a non-empty key"));
        }
        let val = std::str::from_utf8(val).map_err(|_| bad("metadata value", "UTF-8"))?;
        out.push((key.to_owned(), val.to_owned()));
        b = b.get(v0 + val_len..).unwrap_or(&[]);
    }
    Ok(out)
}
