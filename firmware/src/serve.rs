//! The send loop: poses from the frames (inline or from the workers) onto the link,
//! heartbeats and status between them, the status LED; then the final status and the
//! run's summary.

use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use f2m_runtime::capture::SourceStats;
use f2m_runtime::clock::monotonic_now_ns;
use f2m_runtime::filter::PoseFilter;
use f2m_runtime::frame::FrameLayout;
use f2m_runtime::link::{Heartbeat, Message, Status, TrackingState};

use crate::capture_thread::Shared;
use crate::frames::{Frames, Next};
use crate::link::Link;
use crate::{gpio, STOP};

/// What the send loop works with.
pub struct Loop<'a> {
    pub link: &'a mut Link,
    pub frames: &'a mut Frames,
    pub shared: &'a Shared,
    pub filter: Option<PoseFilter>,
    pub led: Option<gpio::StatusLed<linux_embedded_hal::CdevPin>>,
    pub layout: FrameLayout,
    /// Stop after this many poses (`--frames`).
    pub max_frames: Option<u64>,
    pub heartbeat_ms: u64,
    pub verbose: bool,
    pub t_start: Instant,
}

/// What the send loop counted.
pub struct Totals {
    pub emitted: u64,
    pub send_failed: u64,
    pub pipeline_failed: u64,
    /// Capture -> emit, microseconds, per pose (up to 65536 of them).
    pub latencies_us: Vec<u32>,
}

impl Loop<'_> {
    /// Until stopped, `--frames` poses were sent, or the frames end.
    pub fn run(self) -> Totals {
        let Loop { link, frames, shared, mut filter, mut led, layout, max_frames, heartbeat_ms, verbose, t_start } = self;
        let mut emitted = 0u64;
        let (mut send_failed, mut pipeline_failed) = (0u64, 0u64);
        let mut last_heartbeat = Instant::now() - Duration::from_secs(10);
        let mut last_state = TrackingState::Tracking;
        let mut latencies_us: Vec<u32> = Vec::with_capacity(1 << 16);
        let mut status_due = true;
        loop {
            if STOP.load(Ordering::SeqCst) {
                break;
            }
            if max_frames.is_some_and(|n| emitted >= n) {
                break;
            }
            let state = shared.state();
            if let Some(l) = led.as_mut() {
                let led_state = match state {
                    TrackingState::Tracking => gpio::LedState::Tracking,
                    TrackingState::NoCamera => gpio::LedState::NoCamera,
                    TrackingState::Error => gpio::LedState::Error,
                };
                if let Err(e) = l.update(led_state, t_start.elapsed().as_millis() as u64) {
                    eprintln!("fish2meshd: {e}");
                    led = None;
                }
            }
            if state != last_state {
                status_due = true;
                if let Some(f) = filter.as_mut() {
                    f.reset();
                }
                last_state = state;
            }
            let now = Instant::now();
            if status_due || now - last_heartbeat >= Duration::from_millis(heartbeat_ms) {
                let st = frames.stats();
                let hb = Message::Heartbeat(Heartbeat {
                    frames_captured: shared.captured.load(Ordering::Relaxed),
                    frames_dropped: (st.stale_dropped as u32)
                        .saturating_add(shared.corrupt.load(Ordering::Relaxed))
                        .saturating_add(shared.gaps.load(Ordering::Relaxed)),
                    uptime_ns: t_start.elapsed().as_nanos() as u64,
                });
                let status = Message::Status(Status {
                    state,
                    code: 0,
                    frames_captured: shared.captured.load(Ordering::Relaxed),
                    dropped_stale: st.stale_dropped as u32,
                    dropped_corrupt: shared.corrupt.load(Ordering::Relaxed),
                    camera_reopens: shared.reopens.load(Ordering::Relaxed),
                });
                for m in [hb, status] {
                    if link.send(monotonic_now_ns(), &m).is_err() {
                        send_failed += 1;
                    }
                }
                last_heartbeat = now;
                status_due = false;
            }
            let (info, res) = match frames.next(&layout, Duration::from_millis(100)) {
                Next::Frame(info, res) => (info, res),
                Next::Idle => continue,
                Next::Closed => break,
            };
            let mut packet = match res {
                Ok(p) => p,
                Err(e) => {
                    pipeline_failed += 1;
                    eprintln!("fish2meshd: frame {}: {e}", info.seq);
                    continue;
                }
            };
            if let Some(f) = filter.as_mut() {
                f.apply_link_pose(&mut packet);
            }
            let ts_emit_ns = monotonic_now_ns();
            match link.send(ts_emit_ns, &Message::Pose(packet)) {
                Ok(_) => {}
                Err(e) => {
                    send_failed += 1;
                    if send_failed < 10 {
                        eprintln!("fish2meshd: link: {e}");
                    }
                }
            }
            let lat_us = (ts_emit_ns.saturating_sub(info.ts_capture_ns) / 1000) as u32;
            if latencies_us.len() < latencies_us.capacity() {
                latencies_us.push(lat_us);
            }
            emitted += 1;
            if verbose {
                eprintln!(
                    "pose seq {} head-frame pelvis ({:+.3} {:+.3} {:+.3}) capture->emit {} us",
                    info.seq,
                    packet.joints_in_head_m[0][0],
                    packet.joints_in_head_m[0][1],
                    packet.joints_in_head_m[0][2],
                    lat_us
                );
            }
        }
        Totals { emitted, send_failed, pipeline_failed, latencies_us }
    }
}

/// Stop the workers and the capture thread, send the final status, flush the link and
/// print the run's summary (and its machine-readable line).
pub fn finish(
    link: &mut Link,
    frames: &mut Frames,
    shared: &Shared,
    capture: JoinHandle<SourceStats>,
    totals: Totals,
) -> Result<()> {
    let Totals { emitted, mut send_failed, pipeline_failed, mut latencies_us } = totals;
    STOP.store(true, Ordering::SeqCst);
    frames.close();
    let src_stats = capture.join().map_err(|_| anyhow::anyhow!("the capture thread panicked"))?;
    // Final status, then flush everything handed to the link.
    let st = frames.stats();
    let final_status = Message::Status(Status {
        state: shared.state(),
        code: 0,
        frames_captured: src_stats.frames as u32,
        dropped_stale: st.stale_dropped as u32,
        dropped_corrupt: src_stats.corrupt as u32,
        camera_reopens: src_stats.reopens as u32,
    });
    if link.send(monotonic_now_ns(), &final_status).is_err() {
        send_failed += 1;
    }
    link.flush().context("flushing the link")?;
    latencies_us.sort_unstable();
    let pct = |q: f64| latencies_us.get(((latencies_us.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(0);
    eprintln!(
        "fish2meshd: {emitted} poses emitted; source: {} frames, {} gaps, {} corrupt, {} reopens; stale dropped {}; pipeline errors {pipeline_failed}; link errors {send_failed}; capture->emit p50 {} us p99 {} us max {} us",
        src_stats.frames,
        src_stats.gaps,
        src_stats.corrupt,
        src_stats.reopens,
        st.stale_dropped,
        pct(0.5),
        pct(0.99),
        latencies_us.last().copied().unwrap_or(0)
    );
    // One machine-readable line for tests (tests/vm/run): key=value, rates from the
    // driver's timestamps of consecutive buffers (fps: buffers delivered, flagged ones
    // included; driver_fps: sequence numbers, i.e. the rate the driver produced).
    let stream_s = src_stats.stream_ns as f64 * 1e-9;
    let per_s = |n: u64| if stream_s > 0.0 { n as f64 / stream_s } else { 0.0 };
    eprintln!(
        "fish2meshd: capture summary: frames={} corrupt={} gaps={} reopens={} stale={} emitted={emitted} pipeline_errors={pipeline_failed} stream_s={stream_s:.3} fps={:.2} driver_fps={:.2}",
        src_stats.frames,
        src_stats.corrupt,
        src_stats.gaps,
        src_stats.reopens,
        st.stale_dropped,
        per_s(src_stats.intervals),
        per_s(src_stats.seq_steps),
    );
    Ok(())
}
