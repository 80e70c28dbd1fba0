//! The pipeline's own stages (remap, decode, output) allocate nothing per frame after
//! warm-up: a counting global allocator compares a whole `Pipeline::process` with a bare
//! tract run of the same graph. Whatever `process` allocates beyond the bare run is the
//! project's; it must be zero. tract's own per-run allocations are printed (they are
//! tract's intermediate tensors, see `prior-art.md`).

use f2m_runtime::infer::N_PARAMS;
use f2m_runtime::pipeline::Pose;
use f2m_tests::alloc::counted;

#[global_allocator]
static A: f2m_tests::alloc::Counting = f2m_tests::alloc::Counting;

#[test]
fn pipeline_stages_allocate_nothing_per_frame() {
    let model = f2m_tests::workspace_root().join("tests/fixtures/random_edge.onnx");
    // YUYV: the headset sensor's format; the remap converts to RGB on the fly.
    let (builder, layout) = f2m_tests::pipeline::default_calibration(&model);
    let (w, h) = (layout.width_px, layout.height_px);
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
