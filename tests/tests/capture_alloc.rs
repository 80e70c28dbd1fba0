//! The daemon's per-frame path outside the pipeline and the link allocates nothing in the
//! steady state: a source hands over a frame (here the recording source, looping the
//! demo), the latest-frame-wins handoff copies it into one of its fixed buffers, stale
//! frames are dropped and counted, the consumer takes the newest. Counted with a global
//! allocator. (The pipeline: `pipeline_alloc.rs`; the link: `link_alloc.rs`.)

use std::time::Duration;

use f2m_runtime::capture::{FrameSource, RecordingSource, SourceEvent};
use f2m_runtime::handoff::{self, Consumer, FrameInfo, Producer};

#[global_allocator]
static GLOBAL: f2m_tests::alloc::Counting = f2m_tests::alloc::Counting;

/// One frame from the source into the handoff.
fn publish(source: &mut RecordingSource, producer: &Producer) {
    let mut ok = false;
    let ev = source.next_frame(&mut |f| {
        let info = FrameInfo { seq: f.seq, ts_capture_ns: f.ts_capture_ns, source_gap: f.gap };
        ok = producer.publish(info, f.bytes).is_ok();
    });
    assert!(matches!(ev, SourceEvent::Frame), "{ev:?}");
    assert!(ok, "publish");
}

/// Takes the newest frame; its sequence number and length.
fn take(consumer: &mut Consumer) -> (u32, usize) {
    let t = consumer.take(Duration::from_secs(1)).expect("open").expect("a frame is waiting");
    (t.info.seq, t.bytes.len())
}

// One test in this binary, so no other test thread allocates while counting.
#[test]
fn source_and_handoff_do_not_allocate_per_frame() {
    let mut source = RecordingSource::open(f2m_tests::models("demo/demo.f2mrec"), false, true).unwrap();
    let layout = source.layout();
    let payload = layout.min_payload_len() as usize;
    let (producer, mut consumer) = handoff::channel(handoff::capacity_for(&layout));
    // Warm-up: one pass over the recording (reader buffers sized, the loop taken once).
    for _ in 0..30 {
        publish(&mut source, &producer);
        take(&mut consumer);
    }
    let stale_before = consumer.stats().stale_dropped;
    let before = f2m_tests::alloc::all_threads();
    let mut taken = 0u32;
    for i in 0..300u32 {
        publish(&mut source, &producer);
        if i % 3 == 0 {
            // The consumer is late: this frame is overwritten by the next, dropped, counted.
            publish(&mut source, &producer);
        }
        let (_, len) = take(&mut consumer);
        assert_eq!(len, payload);
        taken += 1;
    }
    let allocations = f2m_tests::alloc::all_threads() - before;
    let stale = consumer.stats().stale_dropped - stale_before;
    assert_eq!(allocations, 0, "{allocations} allocations over {taken} frames");
    assert_eq!(stale, 100, "every overwritten frame counted as stale");
}
