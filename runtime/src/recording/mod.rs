//! The crash-safe recording format (`.f2mrec`): frames as captured, with optional
//! per-frame ground truth, appendable while recording.
//!
//! Contract (normative text and byte tables: `docs/recording.md`):
//! - A file is a header (magic `\x89F2MREC\n`, version, lens calibration as TOML text,
//!   key/value metadata, CRC32), then frame records appended one at a time, then, on
//!   clean close only, an index record and a 16-byte trailer. All integers and floats
//!   are little-endian.
//! - A frame record carries its own magic, length, frame index, V4L2 sequence,
//!   `CLOCK_MONOTONIC` capture time (ns), pixel format (V4L2 fourcc), size, stride, the
//!   payload as captured, an optional versioned ground-truth block, a CRC32 over its
//!   fixed header and a CRC32 over the whole record.
//! - Crash safety: a record is written in full before the next starts, so a crash
//!   leaves at most one torn record at the end. [`Reader::open`] scans headers (seeking
//!   past payloads) when there is no valid index, reports a torn last record as
//!   [`TruncatedTail`] and reads every frame before it. A damaged header is skipped by
//!   searching for the next valid record; a damaged payload fails only that frame's
//!   [`Reader::read_frame`] with [`FrameError::Corrupt`].
//! - [`Writer::append`] re-opens a recording, cuts a torn tail and the index footer, and
//!   continues the numbering.
//! - Reading never panics and never loads the file whole; `read_frame` reuses the
//!   caller's buffer (no allocation once its capacity fits the largest record).
//! - The calibration is kept as text ([`Reader::calibration_toml`]); parsing it is the
//!   lens module's job.

pub mod gt_json;
pub mod import;
mod reader;
pub mod wire;
mod writer;

pub use reader::{
    DamagedRegion, FrameError, FrameMeta, FrameRef, Frames, OpenError, OpenReport, Reader,
    TailReason, TruncatedTail,
};
pub use wire::{gt_flags, GroundTruth, FORMAT_VERSION};
pub use writer::{
    AppendError, AppendReport, CreateError, FinishError, FinishReport, NewFrame, SyncPolicy,
    WriteError, Writer, WriterOptions,
};

pub use crate::frame::{to_rgb8, FrameLayout, PixelFormat};

use wire::{header, FILE_MAGIC, MAX_HEADER_TEXT_LEN};


/// The file header: calibration text and metadata.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Header {
    /// Format version (as read; the writer always writes [`FORMAT_VERSION`]).
    pub version: u16,
    /// Total header bytes (as read; the first record starts here).
    pub header_len: u32,
    /// The lens calibration file's text (TOML).
    pub calibration_toml: String,
    /// Free-form key/value pairs in file order, e.g. `producer`, `synth_seed`, `split`.
    pub metadata: Vec<(String, String)>,
}

impl Header {
    /// A header for a new recording with this calibration text.
    pub fn new(calibration_toml: impl Into<String>) -> Self {
        Self {
            version: FORMAT_VERSION,
            header_len: 0,
            calibration_toml: calibration_toml.into(),
            metadata: Vec::new(),
        }
    }

    /// Adds a metadata pair.
    pub fn with_meta(mut self, key: impl Into<String>, value: impl Into<String>) -> Self {
        self.metadata.push((key.into(), value.into()));
        self
    }

    /// The first value stored under `key`.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.metadata
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// The header's bytes, CRC included. Errors give (field, expected, found).
    pub(crate) fn emit(&self) -> Result<Vec<u8>, (&'static str, String, String)> {
        let calib = self.calibration_toml.as_bytes();
        let mut meta = Vec::new();
        for (k, v) in &self.metadata {
            let kl = u16::try_from(k.len())
                .ok()
                .filter(|&n| n > 0)
                .ok_or_else(|| {
                    (
                        "metadata key",
                        "1 to 65535 bytes".to_owned(),
                        format!("{} bytes ({k:?})", k.len()),
                    )
                })?;
            let vl = u32::try_from(v.len()).map_err(|_| {
                (
                    "metadata value",
                    "under 4 GiB".to_owned(),
                    format!("{} bytes", v.len()),
                )
            })?;
            meta.extend_from_slice(&kl.to_le_bytes());
            meta.extend_from_slice(k.as_bytes());
            meta.extend_from_slice(&vl.to_le_bytes());
            meta.extend_from_slice(v.as_bytes());
        }
        let limit = MAX_HEADER_TEXT_LEN as usize;
        if calib.len() > limit {
            return Err((
                "calibration_len",
                format!("at most {limit}"),
                calib.len().to_string(),
            ));
        }
        if meta.len() > limit {
            return Err((
                "metadata_len",
                format!("at most {limit}"),
                meta.len().to_string(),
            ));
        }
        let total = header::MIN_LEN + calib.len() + meta.len();
        let mut b = Vec::with_capacity(total);
        b.extend_from_slice(&FILE_MAGIC);
        b.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        b.extend_from_slice(&0u16.to_le_bytes());
        b.extend_from_slice(&(total as u32).to_le_bytes());
        b.extend_from_slice(&(calib.len() as u32).to_le_bytes());
        b.extend_from_slice(&(meta.len() as u32).to_le_bytes());
        b.extend_from_slice(calib);
        b.extend_from_slice(&meta);
        let crc = wire::CRC32.checksum(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        Ok(b)
    }
}
