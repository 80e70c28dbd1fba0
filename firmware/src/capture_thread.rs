//! The capture thread: frames from the source into the latest-frame-wins handoff, the
//! camera reopened with backoff when it goes, the counters the status packets show.

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU8, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use anyhow::{Context, Result};
use f2m_runtime::capture::{FrameSource, SourceEvent, SourceStats};
use f2m_runtime::handoff::{self, FrameInfo};
use f2m_runtime::link::TrackingState;

use crate::STOP;

/// Shared between the threads: what the status LED and status packets show.
pub struct Shared {
    pub state: AtomicU8,
    pub reopens: AtomicU32,
    pub corrupt: AtomicU32,
    pub gaps: AtomicU32,
    pub captured: AtomicU32,
    pub source_done: AtomicBool,
}

impl Shared {
    pub fn new() -> Self {
        Shared {
            state: AtomicU8::new(TrackingState::Tracking as u8),
            reopens: AtomicU32::new(0),
            corrupt: AtomicU32::new(0),
            gaps: AtomicU32::new(0),
            captured: AtomicU32::new(0),
            source_done: AtomicBool::new(false),
        }
    }

    /// The tracking state the capture thread last stored.
    pub fn state(&self) -> TrackingState {
        TrackingState::from_u8(self.state.load(Ordering::Relaxed)).unwrap_or(TrackingState::Error)
    }
}

/// Start the capture thread; `lossless`: wait for the inference side before each frame
/// (a recording replayed as fast as possible) instead of overwriting stale frames. It
/// returns the source's statistics when the source ends or the daemon stops.
pub fn spawn(
    mut source: Box<dyn FrameSource>,
    producer: handoff::Producer,
    cap_shared: Arc<Shared>,
    lossless: bool,
) -> Result<JoinHandle<SourceStats>> {
    std::thread::Builder::new()
        .name("capture".into())
        .spawn(move || {
            let mut backoff = Duration::from_millis(100);
            while !STOP.load(Ordering::SeqCst) {
                if lossless && !producer.wait_idle(Duration::from_millis(100)) {
                    continue;
                }
                let mut publish_err = None;
                let ev = source.next_frame(&mut |f| {
                    let info = FrameInfo { seq: f.seq, ts_capture_ns: f.ts_capture_ns, source_gap: f.gap };
                    if let Err(e) = producer.publish(info, f.bytes) {
                        publish_err = Some(e);
                    }
                });
                let st = source.stats();
                cap_shared.captured.store(st.frames as u32, Ordering::Relaxed);
                cap_shared.corrupt.store(st.corrupt as u32, Ordering::Relaxed);
                cap_shared.gaps.store(st.gaps as u32, Ordering::Relaxed);
                if let Some(e) = publish_err {
                    if matches!(e, handoff::PublishError::Closed) {
                        break;
                    }
                    eprintln!("fish2meshd: {e}; frame dropped");
                }
                match ev {
                    SourceEvent::Frame => {
                        backoff = Duration::from_millis(100);
                        cap_shared.state.store(TrackingState::Tracking as u8, Ordering::Relaxed);
                    }
                    SourceEvent::Dropped => {}
                    SourceEvent::End => break,
                    SourceEvent::Lost(why) => {
                        cap_shared.state.store(TrackingState::NoCamera as u8, Ordering::Relaxed);
                        eprintln!("fish2meshd: camera lost: {why}");
                        loop {
                            if STOP.load(Ordering::SeqCst) {
                                break;
                            }
                            std::thread::sleep(backoff);
                            match source.reopen() {
                                Ok(()) => {
                                    cap_shared.reopens.fetch_add(1, Ordering::Relaxed);
                                    eprintln!("fish2meshd: camera back: {}", source.describe());
                                    break;
                                }
                                Err(e) => {
                                    eprintln!("fish2meshd: reopen failed: {e}; retrying in {:?}", backoff * 2);
                                    backoff = (backoff * 2).min(Duration::from_secs(2));
                                }
                            }
                        }
                    }
                }
            }
            cap_shared.source_done.store(true, Ordering::SeqCst);
            producer.close();
            source.stats()
        })
        .context("starting the capture thread")
}
