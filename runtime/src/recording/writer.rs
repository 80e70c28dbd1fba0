//! Writing a recording: create, append one record at a time, close with an index.

use std::fs::{File, OpenOptions};
use std::io::{self, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::reader::{OpenError, Reader, TruncatedTail};
use super::wire::{self, frame, gt, GroundTruth, RecordHeader, CRC32, MAX_GT_LEN, MAX_PAYLOAD_LEN};
use super::Header;
use crate::frame::{FrameLayout, LayoutError};

/// When the writer asks the OS to put written records on the storage (`fsync`).
///
/// Every record is handed to the OS (`write`) as soon as it is complete, so a crash of
/// the process loses nothing; `fsync` is what survives a power loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SyncPolicy {
    /// Only in [`Writer::finish`] (and after creating or re-opening the file).
    OnClose,
    /// After every record: at most the frame being written is lost; slow on SD cards.
    EveryFrame,
    /// After every `n` records.
    EveryFrames(u32),
    /// When at least this long has passed since the last sync, after a record.
    Interval(Duration),
}

/// Writer settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WriterOptions {
    pub sync: SyncPolicy,
    /// Write the index footer in [`Writer::finish`] (O(1) open). Default true.
    pub write_index: bool,
}

impl Default for WriterOptions {
    /// `Interval(1 s)` and an index: a power loss costs at most about a second.
    fn default() -> Self {
        Self {
            sync: SyncPolicy::Interval(Duration::from_secs(1)),
            write_index: true,
        }
    }
}

/// One frame to append.
#[derive(Clone, Copy, Debug)]
pub struct NewFrame<'a> {
    pub v4l2_sequence: u32,
    /// `CLOCK_MONOTONIC` at capture, nanoseconds.
    pub ts_capture_ns: u64,
    pub layout: FrameLayout,
    /// Bytes as captured (trimmed to V4L2's `bytesused`).
    pub payload: &'a [u8],
    pub ground_truth: Option<&'a GroundTruth>,
}

/// Why [`Writer::create`] failed.
#[derive(Debug, thiserror::Error)]
pub enum CreateError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
    #[error("{}: header field `{field}`: expected {expected}, found {found}", path.display())]
    Header {
        path: PathBuf,
        field: &'static str,
        expected: String,
        found: String,
    },
}

/// Why [`Writer::append`] failed.
#[derive(Debug, thiserror::Error)]
pub enum AppendError {
    #[error(transparent)]
    Open(#[from] OpenError),
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
}

/// Why [`Writer::write_frame`] failed. The file still ends after the last complete record.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("{}: frame {index}: {source}", path.display())]
    Io {
        path: PathBuf,
        index: u32,
        source: io::Error,
    },
    #[error("{}: frame {index}: {source}", path.display())]
    Layout {
        path: PathBuf,
        index: u32,
        source: LayoutError,
    },
    #[error("{}: frame {index}: field `payload_len`: expected at most {MAX_PAYLOAD_LEN}, found {found}", path.display())]
    PayloadTooLarge {
        path: PathBuf,
        index: u32,
        found: usize,
    },
    #[error("{}: frame {index}: field `frame_index`: expected at most {max} frames per recording", path.display())]
    Full { path: PathBuf, index: u32, max: u32 },
    #[error("{}: a previous write failed and could not be rolled back; re-open with Writer::append", path.display())]
    Poisoned { path: PathBuf },
}

/// Why [`Writer::finish`] failed. The frames are intact; only the index may be missing.
#[derive(Debug, thiserror::Error)]
pub enum FinishError {
    #[error("{}: writing the index footer: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
    #[error("{}: a previous write failed and could not be rolled back", path.display())]
    Poisoned { path: PathBuf },
}

/// What [`Writer::append`] found and repaired.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AppendReport {
    /// Frames already in the file; the next frame gets this index.
    pub frames: u32,
    /// The torn record that was cut off, if any.
    pub truncated_tail: Option<TruncatedTail>,
    /// Bytes removed from the end (torn tail and/or old index footer).
    pub removed_bytes: u64,
    /// The file had an index footer (removed; a new one is written on finish).
    pub had_index: bool,
    /// Frames whose headers are damaged (kept; they read as corrupt).
    pub damaged_frames: u32,
}

/// What [`Writer::finish`] wrote.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FinishReport {
    pub frames: u32,
    pub file_len: u64,
    pub indexed: bool,
}

/// Appends frames to a recording, one complete record per `write` sequence.
///
/// Dropping the writer without [`Writer::finish`] leaves a valid recording without an
/// index footer (readers scan it); records not yet synced may be lost on power loss.
pub struct Writer {
    file: File,
    path: PathBuf,
    /// End of the last complete record.
    end: u64,
    offsets: Vec<u64>,
    options: WriterOptions,
    unsynced: u32,
    last_sync: Instant,
    poisoned: bool,
}

impl Writer {
    /// Creates (or truncates) `path` and writes the file header, synced.
    pub fn create(
        path: impl AsRef<Path>,
        header: &Header,
        options: WriterOptions,
    ) -> Result<Self, CreateError> {
        let path = path.as_ref();
        let bytes = header
            .emit()
            .map_err(|(field, expected, found)| CreateError::Header {
                path: path.into(),
                field,
                expected,
                found,
            })?;
        let io = |source| CreateError::Io {
            path: path.into(),
            source,
        };
        let mut file = File::create(path).map_err(io)?;
        file.write_all(&bytes).map_err(io)?;
        file.sync_all().map_err(io)?;
        Ok(Self::new(
            file,
            path,
            bytes.len() as u64,
            Vec::new(),
            options,
        ))
    }

    /// Re-opens `path` to add frames: validates it, cuts a torn tail and the old index
    /// footer, and continues the frame numbering.
    pub fn append(
        path: impl AsRef<Path>,
        options: WriterOptions,
    ) -> Result<(Self, AppendReport), AppendError> {
        let path = path.as_ref();
        let reader = Reader::open(path)?;
        let rep = reader.report().clone();
        let offsets = reader.offsets().to_vec();
        drop(reader);
        let io = |source| AppendError::Io {
            path: path.into(),
            source,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .map_err(io)?;
        let keep = rep.frames_end;
        if keep < rep.file_len {
            file.set_len(keep).map_err(io)?;
            file.sync_all().map_err(io)?;
        }
        file.seek(SeekFrom::Start(keep)).map_err(io)?;
        let report = AppendReport {
            frames: offsets.len() as u32,
            truncated_tail: rep.truncated_tail,
            removed_bytes: rep.file_len - keep,
            had_index: rep.indexed,
            damaged_frames: rep.damaged.iter().map(|d| d.frames).sum(),
        };
        Ok((Self::new(file, path, keep, offsets, options), report))
    }

    fn new(file: File, path: &Path, end: u64, offsets: Vec<u64>, options: WriterOptions) -> Self {
        Self {
            file,
            path: path.into(),
            end,
            offsets,
            options,
            unsynced: 0,
            last_sync: Instant::now(),
            poisoned: false,
        }
    }

    /// Frames in the file so far (the next frame's index).
    pub fn frame_count(&self) -> u32 {
        self.offsets.len() as u32
    }

    /// Bytes in the file so far.
    pub fn len_bytes(&self) -> u64 {
        self.end
    }

    /// Appends one frame record and hands it to the OS; syncs as the policy says.
    /// Returns the frame's index. On error the partial record is cut off again.
    ///
    /// No allocation except the amortised growth of the in-memory offset table (8
    /// bytes a frame).
    pub fn write_frame(&mut self, f: &NewFrame<'_>) -> Result<u32, WriteError> {
        let index = self.frame_count();
        if self.poisoned {
            return Err(WriteError::Poisoned {
                path: self.path.clone(),
            });
        }
        let max = wire::max_indexed_frames();
        if index >= max {
            return Err(WriteError::Full {
                path: self.path.clone(),
                index,
                max,
            });
        }
        f.layout
            .check(f.payload.len())
            .map_err(|source| WriteError::Layout {
                path: self.path.clone(),
                index,
                source,
            })?;
        let payload_len = u32::try_from(f.payload.len())
            .ok()
            .filter(|&n| n <= MAX_PAYLOAD_LEN)
            .ok_or_else(|| WriteError::PayloadTooLarge {
                path: self.path.clone(),
                index,
                found: f.payload.len(),
            })?;
        let mut gt_block = [0u8; gt::V1_LEN];
        let gt_len = match f.ground_truth {
            Some(g) => {
                g.emit(&mut gt_block);
                gt::V1_LEN
            }
            None => 0,
        };
        const _: () = assert!(gt::V1_LEN as u32 <= MAX_GT_LEN);
        let h = RecordHeader {
            record_len: RecordHeader::implied_len(payload_len, gt_len as u32) as u32,
            frame_index: index,
            v4l2_sequence: f.v4l2_sequence,
            ts_capture_ns: f.ts_capture_ns,
            pixel_fourcc: f.layout.pixel_format.fourcc(),
            width_px: f.layout.width_px,
            height_px: f.layout.height_px,
            stride_bytes: f.layout.stride_bytes,
            payload_len,
            gt_len: gt_len as u32,
        };
        let mut hb = [0u8; frame::HEADER_LEN];
        h.emit(&mut hb);
        let gt_bytes = gt_block.get(..gt_len).unwrap_or(&[]);
        let mut digest = CRC32.digest();
        digest.update(&hb);
        digest.update(f.payload);
        digest.update(gt_bytes);
        let crc = digest.finalize().to_le_bytes();
        let written = (|| {
            self.file.write_all(&hb)?;
            self.file.write_all(f.payload)?;
            self.file.write_all(gt_bytes)?;
            self.file.write_all(&crc)?;
            self.file.flush()
        })();
        if let Err(source) = written {
            self.roll_back();
            return Err(WriteError::Io {
                path: self.path.clone(),
                index,
                source,
            });
        }
        self.offsets.push(self.end);
        self.end += u64::from(h.record_len);
        self.unsynced += 1;
        let due = match self.options.sync {
            SyncPolicy::OnClose => false,
            SyncPolicy::EveryFrame => true,
            SyncPolicy::EveryFrames(n) => self.unsynced >= n.max(1),
            SyncPolicy::Interval(d) => self.last_sync.elapsed() >= d,
        };
        if due {
            self.sync().map_err(|source| WriteError::Io {
                path: self.path.clone(),
                index,
                source,
            })?;
        }
        Ok(index)
    }

    /// Cuts a partly written record off so the file ends after the last complete one.
    fn roll_back(&mut self) {
        let ok = self.file.set_len(self.end).is_ok()
            && self.file.seek(SeekFrom::Start(self.end)).is_ok();
        self.poisoned = !ok;
    }

    /// `fsync`s the data written so far.
    pub fn sync(&mut self) -> io::Result<()> {
        self.file.sync_data()?;
        self.unsynced = 0;
        self.last_sync = Instant::now();
        Ok(())
    }

    /// Writes the index footer (if enabled) and syncs. The recording then opens in O(1).
    pub fn finish(mut self) -> Result<FinishReport, FinishError> {
        if self.poisoned {
            return Err(FinishError::Poisoned {
                path: self.path.clone(),
            });
        }
        let path = self.path.clone();
        let io = |source| FinishError::Io { path, source };
        let mut file_len = self.end;
        if self.options.write_index {
            let mut rec =
                Vec::with_capacity(wire::index_record_len(self.frame_count()) as usize + 16);
            wire::emit_index(&self.offsets, &mut rec);
            rec.extend_from_slice(&wire::emit_trailer(self.end));
            if let Err(e) = self.file.write_all(&rec) {
                self.roll_back();
                return Err(io(e));
            }
            file_len += rec.len() as u64;
        }
        self.file.sync_all().map_err(io)?;
        Ok(FinishReport {
            frames: self.frame_count(),
            file_len,
            indexed: self.options.write_index,
        })
    }
}
