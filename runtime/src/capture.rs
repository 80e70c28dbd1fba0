//! Frame sources: a V4L2 camera (`v4l:/dev/videoN`) or a recording (`recording:<path>`).
//!
//! Contract:
//! - [`FrameSource::next_frame`] hands one frame (bytes trimmed to what the driver filled,
//!   its V4L2 sequence number and monotonic capture timestamp) to a callback, or says why
//!   there is none. Nothing is allocated per frame: the camera's buffers are the driver's
//!   mmap'd ones, the recording's is one reused `Vec`.
//! - Sequence gaps (frames the driver lost) are counted in [`SourceStats::gaps`]; buffers
//!   the driver flags as erroneous (`V4L2_BUF_FLAG_ERROR`) or that are shorter than the
//!   format needs are dropped and counted in [`SourceStats::corrupt`].
//! - A camera that disappears (ENODEV, EIO, timeouts) yields [`SourceEvent::Lost`]; the
//!   caller decides when to call [`FrameSource::reopen`] (the daemon backs off
//!   exponentially while its link keeps sending status packets).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::frame::{FrameLayout, PixelFormat};
use crate::recording::Reader;

/// Counters of a source.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SourceStats {
    pub frames: u64,
    /// Frames the driver skipped (sequence gaps).
    pub gaps: u64,
    /// Buffers dropped because the driver flagged them or they were short.
    pub corrupt: u64,
    pub reopens: u64,
    /// Capture-timestamp time covered by consecutive buffers of one stream (not across a
    /// reopen), the sequence numbers it advanced by, and the buffer-to-buffer intervals
    /// it is made of: `seq_steps / stream_ns` is the driver's rate, `intervals / stream_ns`
    /// the rate buffers arrived at.
    pub stream_ns: u64,
    pub seq_steps: u64,
    pub intervals: u64,
}

/// One frame, borrowed from the source until the callback returns.
pub struct Frame<'a> {
    pub layout: FrameLayout,
    pub bytes: &'a [u8],
    pub seq: u32,
    pub ts_capture_ns: u64,
    /// Frames lost right before this one.
    pub gap: u32,
}

/// What [`FrameSource::next_frame`] did.
/// Why a frame source could not be opened or reopened. Every variant names the device or
/// recording; `errno` gives the OS error where there is one (the daemon reports it in its
/// `NoCamera` status).
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// A V4L2 call (or opening the node) failed.
    #[error("{}: {what}: {source}", device.display())]
    Device {
        /// The device node.
        device: PathBuf,
        /// The call: `cannot open`, `VIDIOC_QUERYCAP`, `VIDIOC_S_FMT`, ...
        what: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The node is not a single-planar video capture device.
    #[error("{} ({card}): not a single-planar video capture device", device.display())]
    NotCapture {
        /// The device node.
        device: PathBuf,
        /// The driver's card name.
        card: String,
    },
    /// The driver gave another format or size than asked (`found` vs `asked`).
    #[error("{}: asked for {asked}, the driver gave {found}", device.display())]
    Format {
        /// The device node.
        device: PathBuf,
        /// Format and size asked for.
        asked: String,
        /// What the driver set.
        found: String,
    },
    /// The layout the driver reports cannot hold a frame.
    #[error("{}: {source}", device.display())]
    Layout {
        /// The device node.
        device: PathBuf,
        /// Why.
        #[source]
        source: crate::frame::LayoutError,
    },
    /// A camera came back after an unplug with another format or size.
    #[error("{}: came back as {found}, expected {expected}", device.display())]
    Changed {
        /// The device node.
        device: PathBuf,
        /// Format and size now.
        found: String,
        /// Format and size before.
        expected: String,
    },
    /// A recording source with nothing in it.
    #[error("{}: the recording has no frames", path.display())]
    EmptyRecording {
        /// The recording.
        path: PathBuf,
    },
    /// The recording could not be opened.
    #[error(transparent)]
    Recording(#[from] crate::recording::OpenError),
    /// Its first frame's record could not be read.
    #[error(transparent)]
    RecordingFrame(#[from] crate::recording::FrameError),
}

impl CaptureError {
    /// The OS error number behind it, if any (ENOENT: no device node).
    pub fn errno(&self) -> Option<i32> {
        match self {
            CaptureError::Device { source, .. } => source.raw_os_error(),
            _ => None,
        }
    }
}

fn shape(l: &FrameLayout) -> String {
    format!("{} {}x{}", l.pixel_format, l.width_px, l.height_px)
}

#[derive(Debug)]
pub enum SourceEvent {
    /// A frame went to the callback.
    Frame,
    /// A frame was dropped (flagged or short); try again.
    Dropped,
    /// The end of a recording.
    End,
    /// The camera is gone (unplugged, driver unloaded, stream broken); reopen it.
    Lost(String),
}

pub trait FrameSource: Send {
    fn describe(&self) -> String;
    fn layout(&self) -> FrameLayout;
    fn next_frame(&mut self, f: &mut dyn FnMut(Frame<'_>)) -> SourceEvent;
    /// Try to reopen after [`SourceEvent::Lost`]; `Err` says why it is not back yet.
    fn reopen(&mut self) -> Result<(), CaptureError>;
    fn stats(&self) -> SourceStats;
}

/// The `--source` argument.
#[derive(Clone, Debug, PartialEq)]
pub enum SourceSpec {
    V4l { device: PathBuf },
    Recording { path: PathBuf },
}

impl std::str::FromStr for SourceSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if let Some(p) = s.strip_prefix("v4l:") {
            Ok(SourceSpec::V4l { device: PathBuf::from(p) })
        } else if let Some(p) = s.strip_prefix("recording:") {
            Ok(SourceSpec::Recording { path: PathBuf::from(p) })
        } else {
            Err(format!(
                "--source `{s}`: expected `v4l:/dev/videoN` or `recording:<path>`"
            ))
        }
    }
}

// -------------------------------------------------------------------------------------
// Recording source

/// Frames from a recording, paced by their recorded timestamps (or as fast as possible),
/// re-stamped with this host's monotonic clock at the moment they are "captured", so that
/// latency from capture to emit is measured the same way as with a camera.
pub struct RecordingSource {
    reader: Reader,
    path: PathBuf,
    buf: Vec<u8>,
    next: u32,
    paced: bool,
    /// (first recorded ts, wall instant it was replayed at)
    origin: Option<(u64, Instant)>,
    stats: SourceStats,
    layout: FrameLayout,
    last_seq: Option<u32>,
    /// Recorded capture timestamp of the previous frame of this pass (for the rate).
    last_ts_ns: Option<u64>,
    /// Loop the recording forever (for soak runs); otherwise End after the last frame.
    looping: bool,
}

impl RecordingSource {
    pub fn open(path: PathBuf, paced: bool, looping: bool) -> Result<Self, CaptureError> {
        let mut reader = Reader::open(&path)?;
        if reader.frame_count() == 0 {
            return Err(CaptureError::EmptyRecording { path });
        }
        let meta = reader.read_meta(0)?;
        let layout = meta.layout;
        Ok(RecordingSource {
            reader,
            path,
            buf: Vec::new(),
            next: 0,
            paced,
            origin: None,
            stats: SourceStats::default(),
            layout,
            last_seq: None,
            last_ts_ns: None,
            looping,
        })
    }

    pub fn calibration_toml(&self) -> &str {
        self.reader.calibration_toml()
    }
}

impl FrameSource for RecordingSource {
    fn describe(&self) -> String {
        format!(
            "recording {} ({} frames, {} {}x{})",
            self.path.display(),
            self.reader.frame_count(),
            self.layout.pixel_format,
            self.layout.width_px,
            self.layout.height_px
        )
    }

    fn layout(&self) -> FrameLayout {
        self.layout
    }

    fn next_frame(&mut self, f: &mut dyn FnMut(Frame<'_>)) -> SourceEvent {
        if self.next >= self.reader.frame_count() {
            if !self.looping {
                return SourceEvent::End;
            }
            self.next = 0;
            self.origin = None;
            self.last_seq = None;
            self.last_ts_ns = None;
        }
        let index = self.next;
        self.next += 1;
        let frame = match self.reader.read_frame(index, &mut self.buf) {
            Ok(fr) => fr,
            Err(e) if e.is_corrupt_frame() => {
                eprintln!("capture: {e}; frame skipped");
                self.stats.corrupt += 1;
                return SourceEvent::Dropped;
            }
            Err(e) => return SourceEvent::Lost(e.to_string()),
        };
        let meta = frame.meta;
        if self.paced {
            let now = Instant::now();
            let (t0, w0) = *self.origin.get_or_insert((meta.ts_capture_ns, now));
            let due = w0 + Duration::from_nanos(meta.ts_capture_ns.saturating_sub(t0));
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        let gap = match self.last_seq {
            Some(prev) => meta.v4l2_sequence.wrapping_sub(prev).saturating_sub(1),
            None => 0,
        };
        // The recorded stream's rate, as the camera source measures the driver's: recorded
        // time and sequence numbers covered by consecutive frames of one pass.
        if let (Some(prev_seq), Some(prev_ts)) = (self.last_seq, self.last_ts_ns) {
            self.stats.seq_steps += u64::from(meta.v4l2_sequence.wrapping_sub(prev_seq));
            self.stats.stream_ns += meta.ts_capture_ns.saturating_sub(prev_ts);
            self.stats.intervals += 1;
        }
        self.last_seq = Some(meta.v4l2_sequence);
        self.last_ts_ns = Some(meta.ts_capture_ns);
        self.stats.gaps += gap as u64;
        self.stats.frames += 1;
        f(Frame {
            layout: meta.layout,
            bytes: frame.payload,
            seq: meta.v4l2_sequence,
            ts_capture_ns: crate::clock::monotonic_now_ns(),
            gap,
        });
        SourceEvent::Frame
    }

    fn reopen(&mut self) -> Result<(), CaptureError> {
        let reader = Reader::open(&self.path)?;
        self.reader = reader;
        self.stats.reopens += 1;
        Ok(())
    }

    fn stats(&self) -> SourceStats {
        self.stats
    }
}

// -------------------------------------------------------------------------------------
// V4L2 source

/// What the camera should deliver.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraRequest {
    pub pixel_format: PixelFormat,
    pub width_px: u32,
    pub height_px: u32,
    pub fps: u32,
    pub buffers: u32,
    pub timeout: Duration,
}

pub fn fourcc_of(p: PixelFormat) -> v4l::FourCC {
    match p {
        PixelFormat::Yuyv => v4l::FourCC::new(b"YUYV"),
        PixelFormat::Grey => v4l::FourCC::new(b"GREY"),
        PixelFormat::Rgb24 => v4l::FourCC::new(b"RGB3"),
        PixelFormat::Mjpeg => v4l::FourCC::new(b"MJPG"),
    }
}

/// An open, streaming camera. The stream borrows nothing: `v4l`'s `MmapStream` keeps
/// an `Arc` of the device handle, so the device and its stream move together.
struct Open {
    stream: v4l::io::mmap::Stream<'static>,
    layout: FrameLayout,
    fps_read_back: f64,
}

pub struct V4lSource {
    device: PathBuf,
    request: CameraRequest,
    open: Option<Open>,
    stats: SourceStats,
    last_seq: Option<u32>,
    last_ts_ns: u64,
    layout: FrameLayout,
}

fn open_camera(device: &PathBuf, req: &CameraRequest) -> Result<Open, CaptureError> {
    use v4l::video::Capture;
    let call = |what: &str| {
        let what = what.to_string();
        move |source| CaptureError::Device { device: device.clone(), what, source }
    };
    let dev = v4l::Device::with_path(device).map_err(call("cannot open"))?;
    let caps = dev.query_caps().map_err(call("VIDIOC_QUERYCAP"))?;
    if !caps.capabilities.contains(v4l::capability::Flags::VIDEO_CAPTURE) {
        return Err(CaptureError::NotCapture { device: device.clone(), card: caps.card });
    }
    let mut fmt = dev.format().map_err(call("VIDIOC_G_FMT"))?;
    fmt.width = req.width_px;
    fmt.height = req.height_px;
    fmt.fourcc = fourcc_of(req.pixel_format);
    // Let the driver pick its stride: G_FMT's bytesperline belongs to the previous size
    // (a driver may keep a larger one as line padding, e.g. vivid after scaling).
    fmt.stride = 0;
    let fmt = dev.set_format(&fmt).map_err(call("VIDIOC_S_FMT"))?;
    if fmt.fourcc != fourcc_of(req.pixel_format)
        || fmt.width != req.width_px
        || fmt.height != req.height_px
    {
        return Err(CaptureError::Format {
            device: device.clone(),
            asked: format!("{} {}x{}", req.pixel_format, req.width_px, req.height_px),
            found: format!("{} {}x{}", fmt.fourcc, fmt.width, fmt.height),
        });
    }
    let params = v4l::video::capture::Parameters::with_fps(req.fps);
    let got = dev.set_params(&params).map_err(call(&format!("VIDIOC_S_PARM ({} fps)", req.fps)))?;
    let fps_read_back = if got.interval.numerator > 0 {
        got.interval.denominator as f64 / got.interval.numerator as f64
    } else {
        0.0
    };
    let stride_bytes = if req.pixel_format == PixelFormat::Mjpeg { 0 } else { fmt.stride };
    let layout = FrameLayout { pixel_format: req.pixel_format, width_px: fmt.width, height_px: fmt.height, stride_bytes };
    let min = usize::try_from(layout.min_payload_len()).unwrap_or(usize::MAX);
    layout.check(min).map_err(|source| CaptureError::Layout { device: device.clone(), source })?;
    let mut stream = v4l::io::mmap::Stream::with_buffers(&dev, v4l::buffer::Type::VideoCapture, req.buffers)
        .map_err(call("VIDIOC_REQBUFS/mmap"))?;
    stream.set_timeout(req.timeout);
    Ok(Open { stream, layout, fps_read_back })
}

impl V4lSource {
    /// The frame rate the driver reported after it was set (0 when unknown or closed).
    pub fn fps(&self) -> f64 {
        self.open.as_ref().map_or(0.0, |o| o.fps_read_back)
    }

    pub fn open(device: PathBuf, request: CameraRequest) -> Result<Self, CaptureError> {
        let open = open_camera(&device, &request)?;
        let layout = open.layout;
        eprintln!(
            "capture: {}: {} {}x{} stride {} at {:.2} fps (asked {})",
            device.display(),
            layout.pixel_format,
            layout.width_px,
            layout.height_px,
            layout.stride_bytes,
            open.fps_read_back,
            request.fps
        );
        Ok(V4lSource { device, request, open: Some(open), stats: SourceStats::default(), last_seq: None, last_ts_ns: 0, layout })
    }
}

fn is_gone(e: &std::io::Error) -> bool {
    // ENODEV (unplugged), EIO (driver error), ENXIO/ESHUTDOWN-like failures: the stream
    // cannot be used any more.
    matches!(e.raw_os_error(), Some(19) | Some(5) | Some(6) | Some(32) | Some(108) | Some(9))
}

impl FrameSource for V4lSource {
    fn describe(&self) -> String {
        format!(
            "camera {} ({} {}x{} at {} fps)",
            self.device.display(),
            self.request.pixel_format,
            self.request.width_px,
            self.request.height_px,
            self.request.fps
        )
    }

    fn layout(&self) -> FrameLayout {
        self.layout
    }

    fn next_frame(&mut self, f: &mut dyn FnMut(Frame<'_>)) -> SourceEvent {
        use v4l::io::traits::CaptureStream;
        let Some(open) = self.open.as_mut() else {
            return SourceEvent::Lost("the camera is not open".into());
        };
        let (buf, meta) = match open.stream.next() {
            Ok(x) => x,
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                // v4l's stream cannot go on after a timeout (its next `next` requeues a
                // buffer it never dequeued): drop it and reopen.
                self.open = None;
                return SourceEvent::Lost(format!("{}: no frame within {:?}", self.device.display(), self.request.timeout));
            }
            Err(e) => {
                let gone = is_gone(&e);
                self.open = None;
                return SourceEvent::Lost(format!(
                    "{}: {}{e}",
                    self.device.display(),
                    if gone { "device gone: " } else { "" }
                ));
            }
        };
        let ts_capture_ns = meta.timestamp.sec as u64 * 1_000_000_000 + meta.timestamp.usec as u64 * 1000;
        let gap = match self.last_seq {
            Some(prev) => {
                let steps = meta.sequence.wrapping_sub(prev);
                self.stats.seq_steps += u64::from(steps);
                self.stats.stream_ns += ts_capture_ns.saturating_sub(self.last_ts_ns);
                self.stats.intervals += 1;
                steps.saturating_sub(1)
            }
            None => 0,
        };
        self.last_seq = Some(meta.sequence);
        self.last_ts_ns = ts_capture_ns;
        self.stats.gaps += gap as u64;
        if meta.flags.contains(v4l::buffer::Flags::ERROR) {
            self.stats.corrupt += 1;
            return SourceEvent::Dropped;
        }
        let layout = open.layout;
        let mut used = (meta.bytesused as usize).min(buf.len());
        if layout.pixel_format != PixelFormat::Mjpeg {
            // `bytesused` is `bytesperline * height`: the last row's padding is not part of
            // the image, and the handoff is sized for exactly what the layout needs.
            used = used.min(usize::try_from(layout.min_payload_len()).unwrap_or(usize::MAX));
        }
        let bytes = &buf[..used];
        if layout.check(bytes.len()).is_err() {
            self.stats.corrupt += 1;
            return SourceEvent::Dropped;
        }
        self.stats.frames += 1;
        f(Frame { layout, bytes, seq: meta.sequence, ts_capture_ns, gap });
        SourceEvent::Frame
    }

    fn reopen(&mut self) -> Result<(), CaptureError> {
        self.open = None;
        let open = open_camera(&self.device, &self.request)?;
        if open.layout != self.layout {
            return Err(CaptureError::Changed { device: self.device.clone(), found: shape(&open.layout), expected: shape(&self.layout) });
        }
        self.open = Some(open);
        self.last_seq = None;
        self.stats.reopens += 1;
        Ok(())
    }

    fn stats(&self) -> SourceStats {
        self.stats
    }
}
