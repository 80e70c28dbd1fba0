//! Shared helpers for the integration tests: paths to committed golden vectors and
//! shipped artefacts, resolved from the workspace root so tests run from any directory.

use std::path::PathBuf;

/// The workspace root (the folder holding the root `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// A file under `tests/golden/`.
pub fn golden(name: &str) -> PathBuf {
    workspace_root().join("tests").join("golden").join(name)
}

/// A file under `models/`.
pub fn models(name: &str) -> PathBuf {
    workspace_root().join("models").join(name)
}

/// A counting global allocator for the allocation tests. A test binary installs it with
/// `#[global_allocator] static GLOBAL: f2m_tests::alloc::Counting = f2m_tests::alloc::Counting;`
/// and reads [`alloc::this_thread`] (what the calling thread allocated: the test
/// harness's own threads do not disturb it) or [`alloc::all_threads`] (every thread,
/// for paths that span threads; keep such a binary to one test). Allocations, zeroed
/// allocations and reallocations count; frees do not.
/// xorshift64*: deterministic mutations and draws for tests, without a dependency.
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

pub mod alloc {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;
    use std::sync::atomic::{AtomicU64, Ordering};

    pub struct Counting;

    static ALL: AtomicU64 = AtomicU64::new(0);
    thread_local! {
        static MINE: Cell<u64> = const { Cell::new(0) };
        static MINE_BYTES: Cell<u64> = const { Cell::new(0) };
    }

    fn bump(bytes: usize) {
        ALL.fetch_add(1, Ordering::Relaxed);
        // `try_with`: the slot may be gone while a thread shuts down.
        let _ = MINE.try_with(|c| c.set(c.get() + 1));
        let _ = MINE_BYTES.try_with(|c| c.set(c.get() + bytes as u64));
    }

    // SAFETY: forwards every call to the system allocator unchanged; counting touches
    // only an atomic and a const-initialised thread-local (neither allocates).
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            bump(layout.size());
            unsafe { System.alloc(layout) }
        }
        unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
            bump(layout.size());
            unsafe { System.alloc_zeroed(layout) }
        }
        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            bump(new_size);
            unsafe { System.realloc(ptr, layout, new_size) }
        }
        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            unsafe { System.dealloc(ptr, layout) }
        }
    }

    /// Allocations made so far by the calling thread.
    pub fn this_thread() -> u64 {
        MINE.with(Cell::get)
    }

    /// Allocations made so far by every thread.
    pub fn all_threads() -> u64 {
        ALL.load(Ordering::SeqCst)
    }

    /// Bytes requested so far by the calling thread (allocations and the new sizes of
    /// reallocations).
    pub fn this_thread_bytes() -> u64 {
        MINE_BYTES.with(Cell::get)
    }

    /// Runs `f` and returns its result with the allocations and bytes the calling thread
    /// made during it.
    pub fn counted<R>(f: impl FnOnce() -> R) -> (R, u64, u64) {
        let (a0, b0) = (this_thread(), this_thread_bytes());
        let r = f();
        (r, this_thread() - a0, this_thread_bytes() - b0)
    }
}

/// Pipelines built the way the tools build them, for the end-to-end tests.
pub mod pipeline {
    use std::path::Path;

    use f2m_runtime::frame::{FrameLayout, PixelFormat};
    use f2m_runtime::lens;
    use f2m_runtime::pipeline::{PipelineBuilder, TableSource};
    use f2m_runtime::recording::Reader;
    use f2m_runtime::smpl::{BodyModel, JointDecoder};

    /// The small synthetic recording the replay goldens are made from (4 frames, 128 x 128
    /// RGB24, `f2m synth --size 128x128 --frames 4 --seed 3`).
    pub const REPLAY_RECORDING: &str = "tests/fixtures/replay_small.f2mrec";

    /// The joint decoder of the shipped open body model.
    pub fn open_body_decoder() -> JointDecoder {
        JointDecoder::from_body(&BodyModel::load(&super::models("body/open_body.npz")).unwrap())
    }

    /// A builder for `model` with the shipped `calib/default.toml`, tables built at start,
    /// and the YUYV layout of that sensor (the headset's format).
    pub fn default_calibration(model: &Path) -> (PipelineBuilder, FrameLayout) {
        let calib_path = super::workspace_root().join("calib/default.toml");
        let calib = lens::file::load(&calib_path).unwrap();
        let (w, h) = (calib.width_px, calib.height_px);
        let builder = PipelineBuilder {
            model: model.to_path_buf(),
            calibration: calib,
            calibration_name: calib_path.display().to_string(),
            decoder: open_body_decoder(),
            tables: TableSource::Build,
            use_compiled: false,
        };
        (builder, FrameLayout { pixel_format: PixelFormat::Yuyv, width_px: w, height_px: h, stride_bytes: 2 * w })
    }

    /// The recording `recording` (workspace-relative) and a builder for `model`
    /// (workspace-relative) the way `f2m replay` builds it: the recording's stored
    /// calibration (named `calibration_name`, or `<path> (stored calibration)`), tables
    /// built at start, the open body model's decoder; with the first frame's layout.
    pub fn replay(recording: &str, model: &str, calibration_name: Option<&str>) -> (Reader, PipelineBuilder, FrameLayout) {
        let root = super::workspace_root();
        let rec_path = root.join(recording);
        let mut reader = Reader::open(&rec_path).unwrap();
        let name = calibration_name.map_or_else(|| format!("{} (stored calibration)", rec_path.display()), str::to_owned);
        let calib = lens::file::parse_toml(reader.calibration_toml(), &name, None).unwrap();
        let layout = reader.read_meta(0).unwrap().layout;
        let builder = PipelineBuilder {
            model: root.join(model),
            calibration: calib,
            calibration_name: name,
            decoder: open_body_decoder(),
            tables: TableSource::Build,
            use_compiled: false,
        };
        (reader, builder, layout)
    }
}
