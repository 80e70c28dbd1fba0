//! The pipeline's own stages (remap, decode, output) allocate nothing per frame after
//! warm-up: a counting global allocator compares a whole `Pipeline::process` with a bare
//! tract run of the same graph. Whatever `process` allocates beyond the bare run is the
//! project's; it must be zero. tract's own per-run allocations are printed (they are
//! tract's intermediate tensors, see `prior-art.md`).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use f2m_runtime::frame::{FrameLayout, PixelFormat};
use f2m_runtime::infer::N_PARAMS;
use f2m_runtime::lens;
use f2m_runtime::pipeline::{PipelineBuilder, Pose};
use f2m_runtime::smpl::{BodyModel, JointDecoder};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);
thread_local! { static ON: Cell<bool> = const { Cell::new(false) }; }

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ON.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
            BYTES.fetch_add(l.size() as u64, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ON.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
            BYTES.fetch_add(n as u64, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn counted<R>(f: impl FnOnce() -> R) -> (R, u64, u64) {
    ALLOCS.store(0, Ordering::SeqCst);
    BYTES.store(0, Ordering::SeqCst);
    ON.with(|c| c.set(true));
    let r = f();
    ON.with(|c| c.set(false));
    (r, ALLOCS.load(Ordering::SeqCst), BYTES.load(Ordering::SeqCst))
}

#[test]
fn pipeline_stages_allocate_nothing_per_frame() {
    let calib_path = f2m_tests::workspace_root().join("calib/default.toml");
    let calib = lens::file::load(&calib_path).unwrap();
    let (w, h) = (calib.width_px, calib.height_px);
    let body = BodyModel::load(&f2m_tests::models("body/open_body.npz")).unwrap();
    let builder = PipelineBuilder {
        model: f2m_tests::workspace_root().join("tests/fixtures/random_edge.onnx"),
        calibration: calib,
        calibration_name: calib_path.display().to_string(),
        decoder: JointDecoder::from_body(&body),
        tables: f2m_runtime::pipeline::TableSource::Build,
    };
    // YUYV: the headset sensor's format; the remap converts to RGB on the fly.
    let layout = FrameLayout { pixel_format: PixelFormat::Yuyv, width_px: w, height_px: h, stride_bytes: 2 * w };
    let (mut pipeline, _) = builder.build(layout).unwrap();
    let frame: Vec<u8> = (0..(2 * w * h) as usize).map(|i| (i * 7 % 251) as u8).collect();
    let mut pose = Pose::default();
    for s in 0..3 {
        pipeline.process(&layout, &frame, s, 0, &mut pose).unwrap();
    }
    let mut params = [0.0f32; N_PARAMS];
    let mut worst_extra = 0i64;
    let (mut tract_allocs, mut tract_bytes) = (0, 0);
    for s in 0..10 {
        let (r, a_full, b_full) = counted(|| pipeline.process(&layout, &frame, 10 + s, 0, &mut pose));
        r.unwrap();
        let (r, a_bare, b_bare) = counted(|| pipeline.engine_mut().run(&mut params));
        r.unwrap();
        worst_extra = worst_extra.max(a_full as i64 - a_bare as i64);
        tract_allocs = a_bare;
        tract_bytes = b_bare;
        let _ = b_full;
    }
    println!("tract allocates {tract_allocs} blocks, {tract_bytes} bytes per run of the fixture graph");
    assert!(pose.joints_in_cam_m.iter().all(|j| j.is_finite()));
    assert_eq!(worst_extra, 0, "the pipeline's own stages allocated {worst_extra} blocks in a frame");
}
